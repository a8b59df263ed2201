//! A live run's clock: the log delivered at wall-clock pace, each IMU row at its stamp and
//! each frame at its stamp plus the camera's delivery delay, and what became of each frame.
//!
//! The filter never runs ahead of what has been delivered, and it propagates in the very steps
//! a replay takes, so a live run's solution is the replay's wherever no frame was dropped.
//! While a frame is being matched the filter waits at its capture time; the IMU keeps arriving
//! all the same, and whoever serves the solution live (`Progress::live_estimate`) carries the
//! filter's last estimate forward along it.
//!
//! The frame policy: the newest frame wins. A frame is dropped, unread by the filter, when a
//! newer frame has been delivered by the time the filter is ready for it (the one before
//! still being matched); the dropped frame's row in `updates.csv` says so.

use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant, SystemTime};

use serde::Serialize;

/// The fastest a solution is served, per second.
pub const MAX_OUTPUT_HZ: f64 = 50.0;

/// How a live run is paced and served, and its clock once started.
#[derive(Clone, Debug, Serialize)]
pub struct Realtime {
    /// Solutions served per second.
    pub output_hz: f64,
    /// From a frame's stamp to its delivery, milliseconds: the camera's readout and transfer
    /// (0: the stamp is taken as the frame arrives, as EuRoC and ROS drivers stamp).
    pub frame_delay_ms: f64,
    /// The wall-clock instant of the log's start, the system's UTC then, and that start, ns.
    #[serde(skip)]
    started: Arc<OnceLock<(Instant, SystemTime, i64)>>,
}

impl PartialEq for Realtime {
    fn eq(&self, other: &Self) -> bool {
        self.output_hz == other.output_hz && self.frame_delay_ms == other.frame_delay_ms
    }
}

impl Realtime {
    /// Serving `output_hz` solutions a second, frames delivered `frame_delay_ms` after their
    /// stamps; the clock starts with the run.
    pub fn new(output_hz: f64, frame_delay_ms: f64) -> Self {
        Self {
            output_hz,
            frame_delay_ms,
            started: Arc::new(OnceLock::new()),
        }
    }

    /// Start the clock now, at log time `log_start_ns` (a second start changes nothing).
    pub fn start(&self, log_start_ns: i64) {
        let _ = self
            .started
            .set((Instant::now(), SystemTime::now(), log_start_ns));
    }

    /// The log time delivered by now; None before the clock starts.
    pub fn now_ns(&self) -> Option<i64> {
        let (instant, _, log_start_ns) = self.started.get()?;
        let elapsed = i64::try_from(instant.elapsed().as_nanos()).unwrap_or(i64::MAX);
        Some(log_start_ns.saturating_add(elapsed))
    }

    /// The wall-clock instant log time `t_ns` is delivered at; None before the clock starts.
    pub fn instant_of(&self, t_ns: i64) -> Option<Instant> {
        let (instant, _, log_start_ns) = self.started.get()?;
        let after_ns = u64::try_from(t_ns.saturating_sub(*log_start_ns)).unwrap_or(0);
        Some(*instant + Duration::from_nanos(after_ns))
    }

    /// The system clock's UTC, ns since the Unix epoch, when log time `t_ns` is delivered:
    /// the time a run on its own clock (epoch "relative") gives its outputs, as a receiver
    /// beside the computer would. None before the clock starts.
    pub fn unix_ns_of(&self, t_ns: i64) -> Option<i64> {
        let (_, system, log_start_ns) = self.started.get()?;
        let start = system.duration_since(SystemTime::UNIX_EPOCH).ok()?;
        let start_ns = i64::try_from(start.as_nanos()).ok()?;
        Some(start_ns.saturating_add(t_ns.saturating_sub(*log_start_ns)))
    }

    /// Block until log time `t_ns` has been delivered (and the clock has started).
    pub fn wait_until(&self, t_ns: i64) {
        loop {
            match self.instant_of(t_ns) {
                Some(at) => {
                    let now = Instant::now();
                    if at > now {
                        std::thread::sleep(at - now);
                    }
                    return;
                }
                None => std::thread::sleep(Duration::from_millis(1)),
            }
        }
    }

    /// As [`Self::wait_until`], giving up (false) as soon as `stop` is set: a reader whose run
    /// ended, or never started its clock, must not wait on.
    pub fn wait_until_unless(&self, t_ns: i64, stop: &std::sync::atomic::AtomicBool) -> bool {
        const POLL: Duration = Duration::from_millis(5);
        loop {
            if stop.load(std::sync::atomic::Ordering::Relaxed) {
                return false;
            }
            let now = Instant::now();
            match self.instant_of(t_ns) {
                Some(at) if at <= now => return true,
                Some(at) => std::thread::sleep((at - now).min(POLL)),
                None => std::thread::sleep(POLL),
            }
        }
    }

    /// When the frame stamped `stamp_ns` is delivered, log time.
    pub fn delivery_ns(&self, stamp_ns: i64) -> i64 {
        stamp_ns.saturating_add((self.frame_delay_ms * 1e6).round() as i64)
    }
}

/// A stream shared by its source and a run, as one of the run's options: options compare
/// equal when they share the very stream.
#[derive(Default)]
pub struct Shared<T>(pub Arc<T>);

impl<T> Clone for Shared<T> {
    fn clone(&self) -> Self {
        Self(Arc::clone(&self.0))
    }
}

impl<T> PartialEq for Shared<T> {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.0, &other.0)
    }
}

impl<T> std::fmt::Debug for Shared<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Shared({})", std::any::type_name::<T>())
    }
}

/// What became of one scheduled frame in a live run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameFate {
    /// Its stamp, ns.
    pub stamp_ns: i64,
    /// When it was delivered, log time, ns.
    pub delivered_ns: i64,
    /// When its update (or its refusal) was applied, log time, ns; None where it was dropped.
    pub applied_ns: Option<i64>,
    /// Why it was dropped, where it was.
    pub dropped: Option<String>,
}

impl FrameFate {
    /// From delivery to the update applied, seconds.
    pub fn latency_s(&self) -> Option<f64> {
        self.applied_ns
            .map(|a| (a - self.delivered_ns) as f64 * 1e-9)
    }
}

/// `latency.csv`: each scheduled frame's stamp, delivery, update applied (empty where
/// dropped), latency and why it was dropped.
pub fn write_frame_latency(
    path: &std::path::Path,
    frames: &[FrameFate],
) -> Result<(), vanspr_runlog::Error> {
    use std::fmt::Write as _;
    let mut text = String::from("#stamp [ns],delivered [ns],applied [ns],latency [ms],dropped\n");
    for f in frames {
        let _ = writeln!(
            text,
            "{},{},{},{},{}",
            f.stamp_ns,
            f.delivered_ns,
            f.applied_ns.map_or(String::new(), |a| a.to_string()),
            f.latency_s()
                .map_or(String::new(), |s| format!("{:.3}", s * 1e3)),
            f.dropped
                .as_deref()
                .map_or(String::new(), |d| d.replace(',', ";")),
        );
    }
    vanspr_runlog::write_atomically(path, text.as_bytes())
}

/// How far the estimate can be trusted, as a live output says it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Health {
    /// Aided: an update was accepted within the last [`COASTING_AFTER_S`].
    Aided,
    /// Inertial alone: no update accepted for longer (or none taken, as in free inertial).
    Coasting,
    /// The updater flagged a divergence within the last [`INCONSISTENT_FOR_S`].
    Inconsistent,
}

impl Health {
    /// Its name, as `live.csv` and `summary.json` write it.
    pub fn name(self) -> &'static str {
        match self {
            Health::Aided => "aided",
            Health::Coasting => "coasting",
            Health::Inconsistent => "inconsistent",
        }
    }
}

/// Seconds without an accepted update after which the estimate is coasting.
pub const COASTING_AFTER_S: f64 = 3.0;
/// Seconds after a flagged divergence during which the estimate is inconsistent.
pub const INCONSISTENT_FOR_S: f64 = 10.0;

/// The health of the estimate at `t_ns`, from the last accepted update and the last flagged
/// divergence.
pub fn health_at(
    t_ns: i64,
    last_accepted_ns: Option<i64>,
    last_diverged_ns: Option<i64>,
) -> Health {
    let within =
        |since: Option<i64>, s: f64| since.is_some_and(|at| ((t_ns - at) as f64) * 1e-9 <= s);
    if within(last_diverged_ns, INCONSISTENT_FOR_S) {
        Health::Inconsistent
    } else if within(last_accepted_ns, COASTING_AFTER_S) {
        Health::Aided
    } else {
        Health::Coasting
    }
}

/// The p-th percentile (0 to 100) of `values`, nearest rank; None when empty.
pub fn percentile(values: &[f64], p: f64) -> Option<f64> {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if sorted.is_empty() {
        return None;
    }
    sorted.sort_by(f64::total_cmp);
    let rank = ((p / 100.0) * sorted.len() as f64).ceil() as usize;
    Some(sorted[rank.clamp(1, sorted.len()) - 1])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_take_the_nearest_rank() {
        let values: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&values, 50.0), Some(50.0));
        assert_eq!(percentile(&values, 99.0), Some(99.0));
        assert_eq!(percentile(&values, 100.0), Some(100.0));
        assert_eq!(percentile(&[3.0], 95.0), Some(3.0));
        assert_eq!(percentile(&[], 50.0), None);
    }

    #[test]
    fn the_estimate_coasts_three_seconds_after_its_last_update_and_is_inconsistent_after_a_divergence(
    ) {
        let s = 1_000_000_000;
        assert_eq!(health_at(10 * s, Some(8 * s), None), Health::Aided);
        assert_eq!(health_at(12 * s, Some(8 * s), None), Health::Coasting);
        assert_eq!(health_at(12 * s, None, None), Health::Coasting);
        assert_eq!(
            health_at(12 * s, Some(12 * s), Some(5 * s)),
            Health::Inconsistent
        );
        assert_eq!(health_at(16 * s, Some(16 * s), Some(5 * s)), Health::Aided);
    }

    #[test]
    fn the_clock_delivers_log_time_at_wall_pace_from_its_start() {
        let realtime = Realtime::new(10.0, 20.0);
        assert_eq!(realtime.now_ns(), None);
        realtime.start(5_000_000_000);
        let before = Instant::now();
        realtime.wait_until(5_030_000_000);
        let waited = before.elapsed().as_secs_f64();
        assert!(waited >= 0.029, "waited {waited} s");
        assert!(realtime.now_ns().expect("started") >= 5_030_000_000);
        assert_eq!(realtime.delivery_ns(1_000), 20_001_000);
    }
}

//! The one loop of a run: propagate to each scheduled frame's capture time, ask the update
//! strategy for its measurement and update, record, and write partial solutions as it goes.

use std::collections::BTreeMap;
use std::path::Path;

use vanspr_geodesy::Geodetic;
use vanspr_runlog::solution::UpdateRow;
use vanspr_runlog::RunLog;
use vanspr_ukf::{AugmentedPriors, StateLayout, Ukf};

use crate::baro::BaroAiding;
use crate::checkpoint::Checkpointer;
use crate::options::{Progress, RunOptions};
use crate::propagator::{imu_layout, start_filter, Propagator};
use crate::realtime::{health_at, FrameFate, Health};
use crate::solution::SolutionRecorder;
use crate::FlightError;
use vanspr_stages::{StageClock, StageTotal};

/// How a run aids the inertial solution at its scheduled frames: the tight update (from
/// known landmarks or from vision), the thesis's grid update, or none.
pub trait UpdateStrategy {
    /// The filter it updates: states, priors, anchor.
    fn setup(&self) -> &FilterSetup;
    /// The stamps of the frames it updates with, in time order.
    fn stamps(&self) -> Vec<i64>;
    /// The name of its rows in `updates.csv`.
    fn mode(&self) -> &str;
    /// The IMU time the frame stamped `stamp_ns` was captured at, as the filter knows it.
    fn capture_ns(&self, stamp_ns: i64, filter: &Ukf) -> i64;
    /// After each propagation step of `dt_s` seconds (states that forget as the view moves).
    fn after_step(&mut self, _filter: &mut Ukf, _dt_s: f64) {}
    /// Update with the frame stamped `stamp_ns`, the filter propagated to `capture_ns`; the
    /// frame's row of `updates.csv`.
    fn update(&mut self, stamp_ns: i64, capture_ns: i64, filter: &mut Ukf) -> UpdateRow;
    /// Pass over the frame stamped `stamp_ns` without updating (a live run dropped it): a
    /// strategy that reads frames ahead consumes it, so the next frame is the next one read.
    fn skip(&mut self, _stamp_ns: i64) {}
    /// Divergences flagged so far.
    fn divergences(&self) -> usize;
    /// The update's own options, for `summary.json` (null where it has none).
    fn update_options(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
    /// What of the world it holds in memory and on the device, for `summary.json` (null
    /// where it renders nothing).
    fn world_memory(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
    /// The clock its own stages (rendering, matching) are timed on, which the loop's stages
    /// join; None: the loop times its own alone.
    fn clock(&self) -> Option<&StageClock> {
        None
    }
}

/// The filter a strategy updates.
#[derive(Clone, Debug)]
pub struct FilterSetup {
    /// Its states.
    pub layout: StateLayout,
    /// The augmented states' priors.
    pub priors: AugmentedPriors,
    /// Where the solution's local frame (and the map offsets) are anchored; None: the handoff.
    pub site: Option<Geodetic>,
}

impl FilterSetup {
    /// The inertial states `log`'s IMU calls for, anchored at the handoff: the thesis's 15
    /// states (with scale factors where the sensor file states them), and the barometer's
    /// bias where `baro`.
    pub fn inertial(log: &RunLog, baro: bool) -> Self {
        Self {
            layout: imu_layout(&log.imu.sensor.error_model(), baro),
            priors: AugmentedPriors::default(),
            site: None,
        }
    }
}

/// Free inertial: the handoff and its covariance propagated with no aiding but the
/// barometer's, where it is asked for.
pub struct FreeInertial {
    setup: FilterSetup,
}

impl FreeInertial {
    /// With the inertial states `log`'s IMU calls for, and its barometer where `baro`.
    pub fn new(log: &RunLog, baro: bool) -> Self {
        Self {
            setup: FilterSetup::inertial(log, baro),
        }
    }
}

impl UpdateStrategy for FreeInertial {
    fn setup(&self) -> &FilterSetup {
        &self.setup
    }
    fn stamps(&self) -> Vec<i64> {
        Vec::new()
    }
    fn mode(&self) -> &str {
        "ins"
    }
    fn capture_ns(&self, stamp_ns: i64, _filter: &Ukf) -> i64 {
        stamp_ns
    }
    fn update(&mut self, stamp_ns: i64, _capture_ns: i64, _filter: &mut Ukf) -> UpdateRow {
        no_update_row(stamp_ns, "ins", "free inertial takes no updates".into())
    }
    fn divergences(&self) -> usize {
        0
    }
}

/// What a run produced.
pub struct RunOutput {
    /// The solution.
    pub solution: SolutionRecorder,
    /// One row per frame offered to the updater.
    pub updates: Vec<UpdateRow>,
    /// The filter at the end.
    pub filter: Ukf,
    /// Divergences flagged.
    pub divergences: usize,
    /// The update's own options (null for free inertial and the grid).
    pub update_options: serde_json::Value,
    /// The augmented states' priors the filter started from.
    pub priors: AugmentedPriors,
    /// Where the time went, by stage.
    pub stages: BTreeMap<String, StageTotal>,
    /// What of the world the run held in memory and on the device (null without vision).
    pub world_memory: serde_json::Value,
    /// What the barometer did, where the run used it.
    pub baro: Option<crate::baro::BaroSummary>,
    /// What became of each scheduled frame, in a live run.
    pub live_frames: Option<Vec<FrameFate>>,
    /// Why a live IMU stream failed, where it did: the run ends where the stream did.
    pub imu_stream_failure: Option<String>,
}

/// The `updates.csv` row of a scheduled frame that gave no update, and why.
pub fn no_update_row(t_ns: i64, mode: &str, reason: String) -> UpdateRow {
    UpdateRow {
        t_ns,
        mode: mode.into(),
        matches: 0,
        inliers: 0,
        nis: f64::NAN,
        dof: 0,
        accepted: false,
        reason,
        residual_rms_px: f64::NAN,
        correction_m: 0.0,
        diverged: false,
    }
}

/// Fly `log` from its handoff to its last IMU row, updating at `strategy`'s frames; partial
/// solutions into `checkpoint_dir` every 10 s of log, if given.
pub fn fly(
    log: &RunLog,
    options: &RunOptions,
    strategy: &mut dyn UpdateStrategy,
    progress: &dyn Progress,
    checkpoint_dir: Option<&Path>,
) -> Result<RunOutput, FlightError> {
    let setup = strategy.setup();
    let mut priors = setup.priors.clone();
    let mut baro = match setup.layout.baro_bias {
        true => {
            let (prior, aiding) = BaroAiding::start(log).ok_or(FlightError::NoBaroStart)?;
            priors.baro_bias = Some(prior);
            Some(aiding)
        }
        false => None,
    };
    let mut filter = start_filter(log, &setup.layout, &priors)?;
    let site = setup.site.unwrap_or(filter.mean().nav.pos);
    let mut solution = SolutionRecorder::new(&setup.layout, site);
    solution.record(&filter);
    let imu = crate::imu_feed::imu_rows(log, options);
    let mut propagator = Propagator::new(imu, options.filter_hz);
    let stamps = strategy.stamps();
    let start_ns = log.run.init.timestamp_ns;
    let mut checkpoints = Checkpointer::new(log, checkpoint_dir);
    let mut updates = Vec::new();
    let clock = strategy.clock().cloned().unwrap_or_default();
    let realtime = options.realtime.as_ref();
    let mut live = realtime.map(|rt| {
        // The clock starts with the first row (a live stream's, when it arrives).
        let first_ns = imu.row(0).map_or(start_ns, |r| r.interval_start_ns);
        rt.start(first_ns);
        progress.live_begin(log, options.imu_feed.as_ref(), rt, site);
        LiveState::default()
    });
    // Propagate to a time, paced in a live run, timed as the "propagate" stage.
    macro_rules! propagate_to {
        ($until_ns:expr) => {
            clock.time("propagate", || {
                propagate_paced(
                    &mut propagator,
                    $until_ns,
                    &mut filter,
                    &mut solution,
                    strategy,
                    &mut baro,
                    progress,
                    realtime.zip(live.as_ref()),
                )
            })?
        };
    }
    // A frame captured after the last IMU row cannot be propagated to. The stamps are in
    // time order, so such frames are the last ones, and no frame source is left out of step.
    let last_imu_ns = match options.imu_feed {
        // A live stream's end is not known until it comes.
        Some(_) => i64::MAX,
        None => log.imu.samples.last().map_or(i64::MIN, |r| r.t_ns),
    };
    let frames = match &options.frame_feed {
        Some(feed) => FrameStamps::Live(feed),
        None => FrameStamps::Scheduled(stamps),
    };
    let horizon_ns = (crate::frame_feed::FRAME_HORIZON_S * 1e9) as i64;
    let mut k = 0;
    loop {
        let stamp_ns = match (frames.arrived(k), &frames) {
            (Some(stamp_ns), _) => stamp_ns,
            (None, FrameStamps::Scheduled(_)) => break,
            (None, FrameStamps::Live(feed)) => {
                // No frame yet: one more step, the horizon behind the IMU, unless a frame
                // arrives while it waits.
                let Some(end_ns) = propagator.next_step_end_ns(i64::MAX) else {
                    break;
                };
                if let Some(rt) = realtime {
                    rt.wait_until(end_ns.saturating_add(horizon_ns));
                }
                if feed.0.arrived(k).is_none() {
                    propagate_to!(end_ns);
                }
                continue;
            }
        };
        k += 1;
        progress.frame_done(frames.count(), (stamp_ns - start_ns) as f64 * 1e-9);
        let capture_ns = strategy.capture_ns(stamp_ns, &filter);
        if capture_ns > last_imu_ns {
            let why = format!(
                "captured at {capture_ns} ns, after the IMU stream's last row ({last_imu_ns} ns)"
            );
            updates.push(no_update_row(stamp_ns, strategy.mode(), why));
            continue;
        }
        propagate_to!(capture_ns);
        if let Some(last_ns) = imu.last_ns().filter(|&last| capture_ns > last) {
            // A live stream that ended before this frame's capture.
            let why = format!(
                "captured at {capture_ns} ns, after the IMU stream's last row ({last_ns} ns)"
            );
            updates.push(no_update_row(stamp_ns, strategy.mode(), why));
            continue;
        }
        if let (Some(rt), Some(live)) = (realtime, live.as_mut()) {
            let delivered_ns = rt.delivery_ns(stamp_ns);
            rt.wait_until(delivered_ns);
            if let Some(newer_ns) = frames.newest_delivered_after(k, rt) {
                let why = format!(
                    "dropped: the frame stamped {newer_ns} ns was delivered before this one's update could begin (the newest frame wins)"
                );
                strategy.skip(stamp_ns);
                updates.push(no_update_row(stamp_ns, strategy.mode(), why.clone()));
                live.frames.push(FrameFate {
                    stamp_ns,
                    delivered_ns,
                    applied_ns: None,
                    dropped: Some(why),
                });
                continue;
            }
            let row = clock.time("frame", || {
                strategy.update(stamp_ns, capture_ns, &mut filter)
            });
            live.after_update(&row, capture_ns);
            live.frames.push(FrameFate {
                stamp_ns,
                delivered_ns,
                applied_ns: rt.now_ns(),
                dropped: None,
            });
            progress.live_estimate(&filter, live.health(capture_ns));
            updates.push(row);
        } else {
            let row = clock.time("frame", || {
                strategy.update(stamp_ns, capture_ns, &mut filter)
            });
            updates.push(row);
        }
        checkpoints.after_frame(stamp_ns, &solution, &updates);
    }
    if let FrameStamps::Live(feed) = &frames {
        feed.0.end();
    }
    propagate_to!(i64::MAX);
    let baro = baro.map(|b| b.summary(&filter));
    Ok(RunOutput {
        solution,
        updates,
        baro,
        filter,
        divergences: strategy.divergences(),
        update_options: strategy.update_options(),
        priors,
        stages: clock.totals(),
        world_memory: strategy.world_memory(),
        live_frames: live.map(|l| l.frames),
        imu_stream_failure: options.imu_feed.as_ref().and_then(|f| f.0.failure()),
    })
}

/// The frames the loop takes, in order: the strategy's scheduled ones, or those arriving in
/// the log's folder as the run flies.
enum FrameStamps<'a> {
    Scheduled(Vec<i64>),
    Live(&'a crate::frame_feed::FrameFeed),
}

impl FrameStamps<'_> {
    /// The stamp of frame `k`, where it is known now.
    fn arrived(&self, k: usize) -> Option<i64> {
        match self {
            FrameStamps::Scheduled(stamps) => stamps.get(k).copied(),
            FrameStamps::Live(feed) => feed.0.arrived(k).map(|(stamp_ns, _)| stamp_ns),
        }
    }

    /// How many there are (so far, for live frames).
    fn count(&self) -> usize {
        match self {
            FrameStamps::Scheduled(stamps) => stamps.len(),
            FrameStamps::Live(feed) => feed.0.len(),
        }
    }

    /// The newest frame from the `k`-th on that has been delivered by now, if any.
    fn newest_delivered_after(&self, k: usize, rt: &crate::realtime::Realtime) -> Option<i64> {
        match self {
            FrameStamps::Scheduled(stamps) => stamps
                .get(k..)?
                .iter()
                .rev()
                .find(|&&s| rt.now_ns().is_some_and(|now| now >= rt.delivery_ns(s)))
                .copied(),
            // A live frame is there once it has appeared and its stamp has come.
            FrameStamps::Live(feed) => (k..feed.0.len())
                .rev()
                .filter_map(|i| feed.0.arrived(i).map(|(stamp_ns, _)| stamp_ns))
                .find(|&s| rt.now_ns().is_some_and(|now| now >= rt.delivery_ns(s))),
        }
    }
}

/// A live run's record: each frame's fate, and the times the health is judged from.
#[derive(Default)]
struct LiveState {
    frames: Vec<FrameFate>,
    last_accepted_ns: Option<i64>,
    last_diverged_ns: Option<i64>,
}

impl LiveState {
    fn after_update(&mut self, row: &UpdateRow, capture_ns: i64) {
        if row.accepted {
            self.last_accepted_ns = Some(capture_ns);
        }
        if row.diverged {
            self.last_diverged_ns = Some(capture_ns);
        }
    }

    fn health(&self, t_ns: i64) -> Health {
        health_at(t_ns, self.last_accepted_ns, self.last_diverged_ns)
    }
}

/// Propagate to `until_ns`; in a live run each step waits for its last IMU row to arrive and
/// its estimate is served.
#[allow(clippy::too_many_arguments)]
fn propagate_paced(
    propagator: &mut Propagator<'_>,
    until_ns: i64,
    filter: &mut Ukf,
    solution: &mut SolutionRecorder,
    strategy: &mut dyn UpdateStrategy,
    baro: &mut Option<BaroAiding>,
    progress: &dyn Progress,
    live: Option<(&crate::realtime::Realtime, &LiveState)>,
) -> Result<(), FlightError> {
    propagator.run_until_paced(
        until_ns,
        filter,
        solution,
        |last_row_ns| {
            if let Some((rt, _)) = live {
                rt.wait_until(last_row_ns);
            }
        },
        |f, dt_s| {
            strategy.after_step(f, dt_s);
            if let Some(baro) = baro.as_mut() {
                baro.after_step(f, dt_s);
            }
            if let Some((_, state)) = live {
                progress.live_estimate(f, state.health(f.mean().nav.t_ns));
            }
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::NoProgress;
    use vanspr_sim::{simulate_run, FlightProfile, RunSpec};

    /// A strategy that updates nothing and records what the loop did around each frame: the
    /// time the filter was propagated to (the first IMU row's start plus every step's length),
    /// the capture time asked for, and what `checkpoint_dir/summary.json` said by then.
    struct Recorder<'a> {
        setup: FilterSetup,
        stamps: Vec<i64>,
        capture_shift_ns: i64,
        propagated_ns: f64,
        checkpoint_dir: &'a Path,
        seen: Vec<Seen>,
    }

    /// One frame as the strategy saw it: its stamp, the capture time asked for, the time the
    /// filter was propagated to, and how far the partial solution went by then.
    struct Seen {
        stamp_ns: i64,
        capture_ns: i64,
        propagated_ns: f64,
        checkpoint_through_s: Option<f64>,
    }

    impl UpdateStrategy for Recorder<'_> {
        fn setup(&self) -> &FilterSetup {
            &self.setup
        }
        fn stamps(&self) -> Vec<i64> {
            self.stamps.clone()
        }
        fn mode(&self) -> &str {
            "recorder"
        }
        fn capture_ns(&self, stamp_ns: i64, _filter: &Ukf) -> i64 {
            stamp_ns + self.capture_shift_ns
        }
        fn after_step(&mut self, _filter: &mut Ukf, dt_s: f64) {
            self.propagated_ns += dt_s * 1e9;
        }
        fn update(&mut self, stamp_ns: i64, capture_ns: i64, _filter: &mut Ukf) -> UpdateRow {
            let through_s = std::fs::read_to_string(self.checkpoint_dir.join("summary.json"))
                .ok()
                .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
                .and_then(|s| s["through_s"].as_f64());
            self.seen.push(Seen {
                stamp_ns,
                capture_ns,
                propagated_ns: self.propagated_ns,
                checkpoint_through_s: through_s,
            });
            no_update_row(stamp_ns, "recorder", "recorded".into())
        }
        fn divergences(&self) -> usize {
            0
        }
    }

    /// A 25 s cruise with a frame every second from 0.5 s and one 30 ms after the last IMU row,
    /// each captured 37 ms after its stamp: every frame inside the stream is updated with the
    /// filter propagated to the last IMU row at or before its capture time; the last frame is
    /// refused as captured after the stream and the filter still reaches the last row;
    /// partial solutions are written at the first frame at or past 10 s of log and 10 s after
    /// each one written.
    #[test]
    fn the_loop_propagates_to_each_capture_time_and_checkpoints_every_ten_seconds() {
        let mut profile = FlightProfile::cruise(35.68, -120.75, 250.0, 2000.0, 60.0, 25.0);
        profile.rebuild();
        let log = simulate_run(&RunSpec::hg1700("loop", profile, 3)).log;
        let rows = &log.imu.samples;
        let (first, last) = (rows[0].interval_start_ns, rows[rows.len() - 1].t_ns);
        let start = log.run.init.timestamp_ns;
        let mut stamps: Vec<i64> = (0..)
            .map(|k| start + 500_000_000 + k * 1_000_000_000)
            .take_while(|&t| t + 37_000_000 <= last)
            .collect();
        stamps.push(last + 30_000_000);
        let dir = tempfile::tempdir().expect("a folder");
        let mut recorder = Recorder {
            setup: FilterSetup::inertial(&log, false),
            stamps: stamps.clone(),
            capture_shift_ns: 37_000_000,
            propagated_ns: first as f64,
            checkpoint_dir: dir.path(),
            seen: Vec::new(),
        };
        let options = RunOptions::default();
        let output = fly(&log, &options, &mut recorder, &NoProgress, Some(dir.path()))
            .expect("the run flies");

        let seen = std::mem::take(&mut recorder.seen);
        assert_eq!(
            seen.len(),
            stamps.len() - 1,
            "every frame inside the stream"
        );
        for frame in &seen {
            let (capture, propagated) = (frame.capture_ns, frame.propagated_ns);
            assert_eq!(capture, frame.stamp_ns + 37_000_000);
            let row = rows
                .iter()
                .rev()
                .find(|r| r.t_ns <= capture)
                .expect("a row");
            assert!(
                (propagated - row.t_ns as f64).abs() < 1e3,
                "propagated to {propagated} ns for a capture at {capture} ns (last row {})",
                row.t_ns
            );
        }
        let refused = output.updates.last().expect("a row per frame");
        assert_eq!(output.updates.len(), stamps.len());
        assert!(
            refused.reason.contains("after the IMU stream's last row"),
            "{}",
            refused.reason
        );
        assert!((recorder.propagated_ns - last as f64).abs() < 1e3);
        assert_eq!(output.solution.last().expect("rows").pose.t_ns, last);

        // What the checkpoint said at each frame: nothing before the frame at 10.5 s had
        // been written (the check precedes that frame's own checkpoint), 10.5 s from the
        // next frame on, then 20.5 s.
        let through: Vec<Option<f64>> = seen.iter().map(|s| s.checkpoint_through_s).collect();
        let at = |k: usize| through[k].map(|s| (s * 10.0).round() / 10.0);
        assert!((0..=10).all(|k| at(k).is_none()), "{through:?}");
        assert!((11..=20).all(|k| at(k) == Some(10.5)), "{through:?}");
        assert!((21..seen.len()).all(|k| at(k) == Some(20.5)), "{through:?}");
    }
}

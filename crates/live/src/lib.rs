//! VANSPR's solution served live, beside `vanspr fly --realtime`: the filter's estimates,
//! carried forward along the IMU while the filter is busy with a frame, sent at the output
//! rate to an autopilot over MAVLink (`mavlink_out`) and to GNSS tools as NMEA 0183 over TCP
//! (`nmea`), and recorded as sent in `live.csv` with each output's age.
//!
//! The output thread is the run's IMU clock: it takes each row as it arrives and never waits
//! on vision. An output is due one output period after the last one. It is the filter's own
//! estimate where the filter has one for that instant (the output waits up to
//! [`FILTER_WAIT`] for it), and otherwise the filter's last estimate carried forward through
//! the rows since, by the strapdown mechanization the filter itself runs.
#![deny(missing_docs)]

pub mod clock;
pub mod estimate;
pub mod mavlink_in;
pub mod mavlink_out;
pub mod nmea;
pub mod record;

use std::path::Path;
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::Mutex;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use vanspr_flight::imu_feed::ImuFeed;
use vanspr_flight::realtime::{Health, Realtime};
use vanspr_flight::Progress;
use vanspr_geodesy::{Geodetic, GeoidGrid, LocalTangentFrame};
use vanspr_inertial::ImuSample;
use vanspr_runlog::{Epoch, RunLog};
use vanspr_ukf::Ukf;

use crate::estimate::{carry_forward, LiveFix, Snapshot};
use crate::mavlink_out::MavlinkSender;
use crate::nmea::NmeaServer;
use crate::record::{OutputRecord, Source};

/// The longest an output waits for the filter's estimate of its own instant before carrying
/// the last one forward.
pub const FILTER_WAIT: Duration = Duration::from_millis(4);
/// How often a live IMU stream is looked at for rows arrived.
const LIVE_POLL: Duration = Duration::from_millis(1);

/// Where the live solution goes.
#[derive(Clone, Debug, Default)]
pub struct LiveOptions {
    /// `udp:HOST:PORT`: MAVLink 2 to an autopilot.
    pub mavlink: Option<String>,
    /// The MAVLink system id to send as (the autopilot's own, for a companion computer).
    pub mavlink_system_id: u8,
    /// `tcp:HOST:PORT`: NMEA 0183 to every client that connects.
    pub nmea: Option<String>,
}

/// The outputs, opened before the run so that a port in use or a host that cannot be
/// reached stops it at once.
struct Sinks {
    mavlink: Option<MavlinkSender>,
    nmea: Option<NmeaServer>,
    geoid: Option<GeoidGrid>,
}

struct Running {
    snapshots: mpsc::Sender<Snapshot>,
    worker: JoinHandle<OutputRecord>,
}

/// Serves a live run's solution; the run's progress goes on to `inner`.
pub struct LiveServer<'a> {
    inner: &'a dyn Progress,
    sinks: Mutex<Option<Sinks>>,
    running: Mutex<Option<Running>>,
}

impl<'a> LiveServer<'a> {
    /// Open the outputs `options` names; progress goes on to `inner`.
    pub fn new(options: &LiveOptions, inner: &'a dyn Progress) -> anyhow::Result<Self> {
        let mavlink = options
            .mavlink
            .as_deref()
            .map(|a| MavlinkSender::connect(a, options.mavlink_system_id))
            .transpose()?;
        let nmea = options
            .nmea
            .as_deref()
            .map(|a| {
                let host_port = a.strip_prefix("tcp:").ok_or_else(|| {
                    anyhow::anyhow!("--nmea {a}: give tcp:HOST:PORT (NMEA served over TCP)")
                })?;
                NmeaServer::bind(host_port)
            })
            .transpose()?;
        // Both formats state altitude above mean sea level.
        let geoid = match mavlink.is_some() || nmea.is_some() {
            true => Some(GeoidGrid::egm96().map_err(|e| {
                anyhow::anyhow!("MAVLink and NMEA state altitude above the geoid: {e}")
            })?),
            false => None,
        };
        Ok(Self {
            inner,
            sinks: Mutex::new(Some(Sinks {
                mavlink,
                nmea,
                geoid,
            })),
            running: Mutex::new(None),
        })
    }

    /// Where the NMEA server listens, if it does.
    pub fn nmea_address(&self) -> Option<std::net::SocketAddr> {
        let sinks = self.sinks.lock().ok()?;
        sinks.as_ref()?.nmea.as_ref().map(NmeaServer::address)
    }
}

impl Progress for LiveServer<'_> {
    fn frame_done(&self, frames: usize, log_s: f64) {
        self.inner.frame_done(frames, log_s);
    }

    fn live_begin(
        &self,
        log: &RunLog,
        feed: Option<&ImuFeed>,
        realtime: &Realtime,
        site: Geodetic,
    ) {
        let Some(sinks) = self.sinks.lock().ok().and_then(|mut s| s.take()) else {
            return;
        };
        let (sender, receiver) = mpsc::channel();
        let output = Output {
            rows: log.imu.samples.clone(),
            feed: feed.cloned(),
            realtime: realtime.clone(),
            epoch: log.run.epoch,
            local: LocalTangentFrame::new(site),
            sinks,
        };
        let worker = std::thread::spawn(move || output.serve(receiver));
        if let Ok(mut running) = self.running.lock() {
            *running = Some(Running {
                snapshots: sender,
                worker,
            });
        }
    }

    fn live_estimate(&self, filter: &Ukf, health: Health) {
        if let Ok(running) = self.running.lock() {
            if let Some(running) = running.as_ref() {
                let _ = running.snapshots.send(Snapshot::of(filter, health));
            }
        }
    }

    fn live_end(&self, out: &Path) -> Result<Option<serde_json::Value>, String> {
        let Some(running) = self.running.lock().ok().and_then(|mut r| r.take()) else {
            return Ok(None);
        };
        drop(running.snapshots);
        let record = running
            .worker
            .join()
            .map_err(|_| "the live output thread failed".to_string())?;
        record.write_csv(&out.join("live.csv"))?;
        Ok(Some(record.summary()))
    }
}

/// The output thread's world: the IMU rows it delivers, the clock, the frames and formats.
struct Output {
    /// The rows delivered so far (all of a log's from the start).
    rows: Vec<ImuSample>,
    /// A live stream the rows arrive from instead.
    feed: Option<ImuFeed>,
    realtime: Realtime,
    epoch: Epoch,
    local: LocalTangentFrame,
    sinks: Sinks,
}

impl Output {
    /// Deliver the rows at their stamps and serve the solution until the filter is done.
    fn serve(mut self, snapshots: mpsc::Receiver<Snapshot>) -> OutputRecord {
        let period_ns = (1e9 / self.realtime.output_hz).round() as i64;
        let mut record = OutputRecord::new(&self.local);
        let mut latest: Option<Snapshot> = None;
        let mut delivered = 0usize;
        let mut last_output_ns: Option<i64> = None;
        let mut next_heartbeat_ns = i64::MIN;
        loop {
            // A log's next row is delivered at its stamp; a live stream's when it arrives,
            // which is looked for every millisecond.
            let wait = match &self.feed {
                Some(_) => Some(LIVE_POLL),
                None => self
                    .rows
                    .get(delivered)
                    .and_then(|r| self.realtime.instant_of(r.t_ns))
                    .map(|at| at.saturating_duration_since(Instant::now())),
            };
            let event = match wait {
                Some(wait) => snapshots.recv_timeout(wait),
                None => snapshots.recv().map_err(|_| RecvTimeoutError::Disconnected),
            };
            match event {
                Ok(snapshot) => {
                    // The filter's own estimate, served at once when it is current and an
                    // output is at least half a period old.
                    let t = snapshot.nav.t_ns;
                    let now = self.realtime.now_ns().unwrap_or(t);
                    let current = now - t <= FILTER_WAIT.as_nanos() as i64 + 1_000_000;
                    let half_due = last_output_ns.is_none_or(|last| t - last >= period_ns / 2);
                    if current && half_due {
                        let fix = carry_forward(&snapshot, &[]);
                        self.send(&fix, Source::Filter, &mut record);
                        last_output_ns = Some(t);
                    }
                    latest = Some(snapshot);
                }
                Err(RecvTimeoutError::Timeout) => {
                    match &self.feed {
                        Some(feed) => {
                            let arrived = feed.0.arrived_from(self.rows.len());
                            if arrived.is_empty() {
                                continue;
                            }
                            self.rows.extend(arrived);
                            delivered = self.rows.len();
                        }
                        None => delivered += 1,
                    }
                    let t = self.rows[delivered - 1].t_ns;
                    let due = last_output_ns.is_none_or(|last| t - last >= period_ns);
                    if !due || latest.is_none() {
                        continue;
                    }
                    // The filter's estimate of this very row, if it comes at once.
                    let deadline = Instant::now() + FILTER_WAIT;
                    let mut own = None;
                    while let Some(left) = deadline.checked_duration_since(Instant::now()) {
                        match snapshots.recv_timeout(left) {
                            Ok(s) if s.nav.t_ns >= t => {
                                own = Some(s);
                                break;
                            }
                            Ok(s) => latest = Some(s),
                            Err(_) => break,
                        }
                    }
                    let (fix, source) = match own {
                        Some(s) => {
                            let fix = carry_forward(&s, &[]);
                            latest = Some(s);
                            (fix, Source::Filter)
                        }
                        None => {
                            let Some(s) = latest.as_ref() else { continue };
                            let fix = carry_forward(s, &self.rows[..delivered]);
                            (fix, Source::Carried)
                        }
                    };
                    self.send(&fix, source, &mut record);
                    last_output_ns = Some(fix.t_ns);
                }
                Err(RecvTimeoutError::Disconnected) => break,
            }
            if let (Some(now), Some(s)) = (self.realtime.now_ns(), latest.as_ref()) {
                if now >= next_heartbeat_ns {
                    next_heartbeat_ns = now + 1_000_000_000;
                    if let Some(mavlink) = self.sinks.mavlink.as_mut() {
                        if let Err(e) = mavlink.heartbeat(s.health) {
                            record.send_error(e.to_string());
                        }
                    }
                }
            }
        }
        record
    }

    /// Send `fix` to every output and record it with its age.
    fn send(&mut self, fix: &LiveFix, source: Source, record: &mut OutputRecord) {
        let separation_m = self.sinks.geoid.as_ref().map_or(0.0, |g| {
            g.undulation_m(fix.pos.lat_deg(), fix.pos.lon_deg())
        });
        // A run on its own clock is stamped by the computer's, as a receiver beside it would be.
        let gps = clock::gps_ns(self.epoch, fix.t_ns).or_else(|| {
            self.realtime
                .unix_ns_of(fix.t_ns)
                .and_then(|unix| clock::gps_ns(Epoch::Unix, unix))
        });
        if let Some(mavlink) = self.sinks.mavlink.as_mut() {
            let week = gps.map(clock::gps_week_ms);
            if let Err(e) = mavlink.fix(fix, &self.local, week, separation_m) {
                record.send_error(e.to_string());
            }
        }
        if let Some(nmea) = self.sinks.nmea.as_ref() {
            let utc = gps.map(clock::utc_of_gps);
            nmea.send(&nmea::sentences(fix, utc.as_ref(), separation_m));
        }
        let age_ns = self.realtime.now_ns().map_or(0, |now| now - fix.t_ns);
        record.push(fix, source, age_ns);
    }
}

//! The one loop of a run: propagate to each scheduled frame's capture time, ask the update
//! strategy for its measurement and update, record, and write partial solutions as it goes.

use std::collections::BTreeMap;
use std::path::Path;

use vanspr_geodesy::Geodetic;
use vanspr_runlog::solution::UpdateRow;
use vanspr_runlog::RunLog;
use vanspr_ukf::{AugmentedPriors, StateLayout, Ukf};

use crate::checkpoint::Checkpointer;
use crate::options::{Progress, RunOptions};
use crate::propagator::{imu_layout, start_filter, Propagator};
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
    /// Divergences flagged so far.
    fn divergences(&self) -> usize;
    /// The update's own options, for `summary.json` (null where it has none).
    fn update_options(&self) -> serde_json::Value {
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
    /// states (with scale factors where the sensor file states them).
    pub fn inertial(log: &RunLog) -> Self {
        Self {
            layout: imu_layout(&log.imu.sensor.error_model()),
            priors: AugmentedPriors::default(),
            site: None,
        }
    }
}

/// Free inertial: the handoff and its covariance propagated with no aiding.
pub struct FreeInertial {
    setup: FilterSetup,
}

impl FreeInertial {
    /// With the inertial states `log`'s IMU calls for.
    pub fn new(log: &RunLog) -> Self {
        Self {
            setup: FilterSetup::inertial(log),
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
    let priors = setup.priors.clone();
    let mut filter = start_filter(log, &setup.layout, &setup.priors)?;
    let site = setup.site.unwrap_or(filter.mean().nav.pos);
    let mut solution = SolutionRecorder::new(&setup.layout, site);
    solution.record(&filter);
    let mut propagator = Propagator::new(&log.imu.samples, options.filter_hz);
    let stamps = strategy.stamps();
    let start_ns = log.run.init.timestamp_ns;
    let mut checkpoints = Checkpointer::new(log, checkpoint_dir);
    let mut updates = Vec::new();
    let clock = strategy.clock().cloned().unwrap_or_default();
    // A frame captured after the last IMU row cannot be propagated to. The stamps are in
    // time order, so such frames are the last ones, and no frame source is left out of step.
    let last_imu_ns = log.imu.samples.last().map_or(i64::MIN, |r| r.t_ns);
    for &stamp_ns in &stamps {
        progress.frame_done(stamps.len(), (stamp_ns - start_ns) as f64 * 1e-9);
        let capture_ns = strategy.capture_ns(stamp_ns, &filter);
        if capture_ns > last_imu_ns {
            let why = format!(
                "captured at {capture_ns} ns, after the IMU stream's last row ({last_imu_ns} ns)"
            );
            updates.push(no_update_row(stamp_ns, strategy.mode(), why));
            continue;
        }
        clock.time("propagate", || {
            propagator.run_until(capture_ns, &mut filter, &mut solution, |f, dt_s| {
                strategy.after_step(f, dt_s)
            })
        })?;
        let row = clock.time("frame", || {
            strategy.update(stamp_ns, capture_ns, &mut filter)
        });
        updates.push(row);
        checkpoints.after_frame(stamp_ns, &solution, &updates);
    }
    clock.time("propagate", || {
        propagator.run_until(i64::MAX, &mut filter, &mut solution, |f, dt_s| {
            strategy.after_step(f, dt_s)
        })
    })?;
    Ok(RunOutput {
        solution,
        updates,
        filter,
        divergences: strategy.divergences(),
        update_options: strategy.update_options(),
        priors,
        stages: clock.totals(),
    })
}

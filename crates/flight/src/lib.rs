//! Flies a logged run: the handoff propagated through the IMU stream by the UKF, aided at the
//! scheduled frames by an update strategy, to a recorded solution.
//!
//! The parts, in the order one frame meets them:
//! - [`frames::FrameReader`], the frame source: reads and describes the scheduled frames on a
//!   worker thread, ahead of the filter.
//! - [`run::fly`], the one loop: propagates ([`propagator::Propagator`]) to the frame's capture
//!   time as the strategy states it, asks the [`run::UpdateStrategy`] to update, records the
//!   solution ([`solution::SolutionRecorder`]) and writes partial solutions
//!   ([`checkpoint::Checkpointer`]).
//! - The strategies: [`tight::TightStrategy`] (the full state, time offset, mount and map
//!   states, through `vanspr_updater::LandmarkUpdater`), [`grid::GridStrategy`] (the thesis's
//!   nine-render measurement) and [`run::FreeInertial`] (none).
//! - The tight update's points come from an [`tight::ObservationSource`]: the log's known
//!   landmarks ([`tight::KnownLandmarks`]), or the frames through the vision front end
//!   ([`front_end::FrontEnd::observe`]: track the last matched frame's inliers into a frame
//!   between keyframes ([`tracks::TrackSource`]), else render at the prediction or reuse the
//!   last render, match, retry a starved frame, search a grid of renders after a coast;
//!   back-project). `vanspr_stages::StageClock` times each stage.
#![deny(missing_docs)]

pub mod baro;
pub mod calibration;
pub mod checkpoint;
mod error;
pub mod folder;
pub mod frame_feed;
pub mod frames;
pub mod front_end;
pub mod grid;
pub mod imu_feed;
pub mod observation;
pub mod options;
pub mod propagator;
pub mod realtime;
pub mod run;
pub mod schedule;
pub mod solution;
pub mod tight;
pub mod tracks;
pub mod world_check;

use std::path::Path;

pub use error::FlightError;
pub use options::{FrontEndPath, NoProgress, Progress, RunOptions, SiftOctave};
pub use run::{fly, FilterSetup, RunOutput, UpdateStrategy};
pub use schedule::Schedule;

use vanspr_runlog::RunLog;
use vanspr_updater::grid::GridNoise;
use vanspr_world::World;

use crate::front_end::{world_accuracy, Diagnostics, FrontEnd, VisionSetup};
use crate::tight::{KnownLandmarks, TightStrategy, VisionSource};
use vanspr_stages::StageClock;

/// Free inertial: the handoff and its covariance propagated with no aiding, as fast as it
/// goes (the reference flown beside a live run is not itself live).
pub fn fly_free(log: &RunLog, options: &RunOptions) -> Result<RunOutput, FlightError> {
    let options = RunOptions {
        realtime: None,
        // It takes no frames: the live frames are the aided run's.
        frame_feed: None,
        ..options.clone()
    };
    fly(
        log,
        &options,
        &mut run::FreeInertial::new(log, false),
        &NoProgress,
        None,
    )
}

/// Inertial aided by the log's barometer alone (`baro0/`, where the run uses it): the
/// vertical channel held, the horizontal free. Unlike [`fly_free`], paced where the run is
/// live.
pub fn fly_baro_inertial(
    log: &RunLog,
    options: &RunOptions,
    progress: &dyn Progress,
    checkpoint_dir: Option<&Path>,
) -> Result<RunOutput, FlightError> {
    let mut strategy = run::FreeInertial::new(log, crate::baro::uses_baro(log, options));
    fly(log, options, &mut strategy, progress, checkpoint_dir)
}

/// The tight update from the log's known landmarks (`cam0/landmarks.csv`).
pub fn fly_landmarks(
    log: &RunLog,
    options: &RunOptions,
    progress: &dyn Progress,
    checkpoint_dir: Option<&Path>,
) -> Result<RunOutput, FlightError> {
    let source = KnownLandmarks::new(log, options)?;
    let accuracy = log
        .camera
        .as_ref()
        .and_then(|c| c.landmark_accuracy)
        .unwrap_or_default();
    // The map offsets are anchored at the handoff.
    let init = &log.run.init;
    let site = vanspr_geodesy::Geodetic::from_degrees(init.lat_deg, init.lon_deg, init.h_m);
    let mut strategy = TightStrategy::new(
        log,
        options,
        accuracy,
        site,
        Box::new(source),
        "landmarks",
        StageClock::default(),
    )?;
    fly(log, options, &mut strategy, progress, checkpoint_dir)
}

/// The tight update with vision against `world`: VANSPR. One frame in 25 leaves a side-by-side
/// picture in `diagnostics_dir`, if given.
pub fn fly_vision(
    log: &RunLog,
    world: &World,
    options: &RunOptions,
    diagnostics_dir: Option<&Path>,
    progress: &dyn Progress,
    checkpoint_dir: Option<&Path>,
) -> Result<RunOutput, FlightError> {
    world_check::check_world_for_vision(log, world)?;
    let clock = StageClock::default();
    let VisionSetup {
        camera_stream,
        viewer,
        origin,
        stamps,
        frames,
    } = VisionSetup::new(
        log,
        world,
        options,
        // Global capture rectifies the frame's pixels.
        options.sift_octave == SiftOctave::Adaptive || !world.map_index.is_empty(),
        true,
        &clock,
    )?;
    let capture = vanspr_capture::GlobalCapture::new(world, &viewer.camera);
    let diagnostics = diagnostics_dir.map(|dir| Diagnostics::new(dir, log, camera_stream));
    let front_end = FrontEnd::new(viewer, options, diagnostics, clock.clone(), capture)?;
    let source = VisionSource::new(frames, front_end, stamps, world);
    let mut strategy = TightStrategy::new(
        log,
        options,
        world_accuracy(world),
        origin,
        Box::new(source),
        "tight",
        clock,
    )?;
    fly(log, options, &mut strategy, progress, checkpoint_dir)
}

/// The thesis's grid update against `world`.
pub fn fly_grid(
    log: &RunLog,
    world: &World,
    options: &RunOptions,
    noise: GridNoise,
    progress: &dyn Progress,
    checkpoint_dir: Option<&Path>,
) -> Result<RunOutput, FlightError> {
    world_check::check_world_for_vision(log, world)?;
    let mut strategy = grid::GridStrategy::new(log, world, options, noise)?;
    fly(log, options, &mut strategy, progress, checkpoint_dir)
}

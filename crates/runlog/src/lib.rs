//! Run logs and solutions in the format of `docs/run-log.md` (a copy of the shared spec):
//! EuRoC/ASL folders plus a `run.toml` that georeferences them.
//!
//! - [`RunLog::read`] loads and validates a whole log folder: [`RunToml`] (the handoff),
//!   [`ImuStream`], an optional [`CameraStream`] with its [`LandmarkObservation`]s, an optional
//!   [`BaroStream`], and optional [`Truth`]. Every error names the file, the line and the field.
//! - [`RunLog::write`] writes the same folders (the simulator uses it), so simulated and real
//!   logs share one path. Floats are written in Rust's shortest round-trip form.
//! - [`check`] summarizes what a log holds for `vanspr check-log`.
//! - [`solution`] writes and reads `nav.csv`, `states.csv`, `summary.json`, `trajectory.tum`.
//!
//! Defined behaviour for each kind of bad input is listed in `docs/run-log.md` under
//! "Validation" and tested in this crate. Conventions: `docs/conventions.md`.
#![deny(missing_docs)]

mod baro;
pub mod bounds;
pub mod check;
mod csvio;
mod error;
mod log;
mod problem;
mod run_toml;
mod sensors;
pub mod solution;
mod streams;

pub use baro::{
    pressure_altitude_m, static_pressure_pa, BaroBiasSample, BaroMeasurement, BaroSample,
    BaroSensor, BaroStream, DEFAULT_BARO_SCALE_SIGMA,
};
pub use error::{Error, ErrorKind};
pub use log::{may_simulate_into, LiveParts, RunLog};
pub use problem::Problem;
pub use run_toml::{Epoch, Handoff, RunToml, RUN_FORMAT};
pub use sensors::{
    parse_landmark_accuracy, read_landmark_accuracy, write_landmark_accuracy, CameraSensor,
    ImuSensor, RigidTransform,
};
pub use vanspr_updater::{LandmarkAccuracy, LandmarkObservation};
/// The readers of a log's files on bytes already in memory (the file readers read a file and
/// call these; fuzzing calls them directly). Each names the `path` it is given in its errors.
pub mod parse {
    pub use crate::baro::parse_baro;
    pub use crate::streams::{
        is_plain_file_name, parse_frames, parse_imu, parse_landmarks, parse_tspi,
    };
}
pub use streams::{
    CameraStream, FrameRef, ImuErrorSample, ImuSample, ImuStream, MapVerticalSample, Truth,
    MAX_BRIDGED_GAP_S,
    TruthCalibration, TruthSample,
};

/// Write `contents` to `path` atomically (`vanspr_files::write_atomically`), its failure as
/// this crate's error naming the path it failed on.
pub fn write_atomically(path: &std::path::Path, contents: &[u8]) -> Result<(), Error> {
    vanspr_files::write_atomically(path, contents).map_err(|e| Error::io(&e.path, e.source))
}

#[cfg(test)]
mod tests;

//! Run logs and solutions in the format of `docs/run-log.md` (a copy of the shared spec):
//! EuRoC/ASL folders plus a `run.toml` that georeferences them.
//!
//! - [`RunLog::read`] loads and validates a whole log folder: [`RunToml`] (the handoff),
//!   [`ImuStream`], an optional [`CameraStream`] with its [`LandmarkObservation`]s, and
//!   optional [`Truth`]. Every error names the file, the line and the field.
//! - [`RunLog::write`] writes the same folders (the simulator uses it), so simulated and real
//!   logs share one path. Floats are written in Rust's shortest round-trip form.
//! - [`check`] summarizes what a log holds for `vanspr check-log`.
//! - [`solution`] writes and reads `nav.csv`, `states.csv`, `summary.json`, `trajectory.tum`.
//!
//! Defined behaviour for each kind of bad input is listed in `docs/run-log.md` under
//! "Validation" and tested in this crate. Conventions: `docs/conventions.md`.
#![deny(missing_docs)]

pub mod check;
mod csvio;
mod error;
mod log;
mod run_toml;
mod sensors;
pub mod solution;
mod streams;

pub use error::{Error, ErrorKind};
pub use log::{Problem, RunLog};
pub use run_toml::{Epoch, Handoff, RunToml, RUN_FORMAT};
pub use sensors::{CameraSensor, ImuSensor, LandmarkAccuracy, RigidTransform};
/// The readers of a log's files on bytes already in memory (the file readers read a file and
/// call these; fuzzing calls them directly). Each names the `path` it is given in its errors.
pub mod parse {
    pub use crate::streams::{parse_frames, parse_imu, parse_landmarks, parse_tspi};
}
pub use streams::{
    CameraStream, FrameRef, ImuErrorSample, ImuSample, ImuStream, LandmarkObservation,
    MapVerticalSample, Truth, TruthCalibration, TruthSample,
};

/// Write `contents` to `path` atomically: a temporary file in the same folder, then a rename,
/// so a reader never sees a half-written file and an interrupted write loses nothing.
pub fn write_atomically(path: &std::path::Path, contents: &[u8]) -> Result<(), Error> {
    use std::io::Write;
    let dir = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(std::path::Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let file_name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = dir.join(format!(".{file_name}.tmp{}", std::process::id()));
    let mut file = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
    file.write_all(contents)
        .and_then(|_| file.sync_all())
        .map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests;

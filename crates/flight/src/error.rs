//! Why a run cannot be flown or written, each error naming the file or part at fault.

use std::path::PathBuf;

/// Why a run cannot be flown or its solution written.
#[derive(Debug, thiserror::Error)]
pub enum FlightError {
    /// The log has no camera stream, which this update needs.
    #[error("{log}: the log has no cam0/ to see with")]
    NoCamera {
        /// The run-log folder.
        log: PathBuf,
    },
    /// The landmark update was asked for, and the log has no landmarks.
    #[error("{log}: no cam0/landmarks.csv to update with")]
    NoLandmarks {
        /// The run-log folder.
        log: PathBuf,
    },
    /// The handoff or the sensors' models give no filter to start from.
    #[error("the filter cannot start from the handoff")]
    Filter(#[source] vanspr_ukf::UkfError),
    /// The tight update's setup is inconsistent (the layout, the rig).
    #[error("the tight update cannot start")]
    Updater(#[source] vanspr_updater::UpdaterError),
    /// The renderer cannot start on this world and camera.
    #[error("cannot start the renderer")]
    Renderer(#[source] vanspr_render::RenderError),
    /// OpenCV's matcher cannot start.
    #[error("cannot start the matcher")]
    Matcher(#[source] vanspr_vision::VisionError),
    /// The run carries the barometer's bias but no sample lies near the handoff to fix it.
    #[error("the barometer has no sample within 1 s of the handoff to find its bias from")]
    NoBaroStart,
    /// The estimate left the physical envelope: the log's IMU stream is not a flight's, or the
    /// filter diverged beyond recovery.
    #[error("the solution diverged at {t_ns} ns: {what}; the IMU stream is not a flight's (check-log shows its problems), or the filter diverged beyond recovery")]
    Diverged {
        /// The end of the step that left the envelope.
        t_ns: i64,
        /// Which bound it crossed.
        what: String,
    },
    /// The world cannot serve this log's vision (no imagery, or out of the aircraft's reach).
    #[error("the world {world:?} cannot be flown with vision: {why}")]
    WorldUnusable {
        /// The world's name.
        world: String,
        /// Why not.
        why: String,
    },
    /// The output folder cannot be made.
    #[error("cannot create the output folder {dir}")]
    CreateDir {
        /// The folder.
        dir: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A solution file cannot be written.
    #[error("cannot write the solution into {dir}")]
    Write {
        /// The output folder.
        dir: PathBuf,
        /// Which file and why.
        #[source]
        source: vanspr_runlog::Error,
    },
}

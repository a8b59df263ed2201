//! Why a run cannot be simulated.

use std::path::PathBuf;

/// Why a scenario or suite cannot be read, or its run simulated and written.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// The file is not TOML, or not of a scenario's or suite's shape.
    #[error(transparent)]
    Toml(#[from] toml::de::Error),
    /// A setting is out of range or contradicts another; the message names it.
    #[error("{0}")]
    Invalid(String),
    /// A file or folder of the simulated run cannot be made, moved or removed.
    #[error("{path}: cannot {what}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What was being done.
        what: &'static str,
        /// Why not.
        #[source]
        source: std::io::Error,
    },
    /// A frame cannot be written.
    #[error("{path}: cannot write the frame")]
    Frame {
        /// The frame's file.
        path: PathBuf,
        /// Why not.
        #[source]
        source: image::ImageError,
    },
    /// The truth world cannot be rendered.
    #[error("cannot render the truth frames")]
    Render(#[source] vanspr_render::RenderError),
    /// The model world's files could not be read.
    #[error(transparent)]
    World(#[from] vanspr_world::PackageError),
    /// The run log cannot be written.
    #[error("cannot write the run log")]
    Log(#[source] vanspr_runlog::Error),
}

impl SimError {
    /// The same error with its setting's place in front (`imu.grade: ...`).
    pub(crate) fn under(self, place: &str) -> Self {
        match self {
            SimError::Invalid(message) => SimError::Invalid(format!("{place}: {message}")),
            other => other,
        }
    }
}

//! Why a world cannot be built, each error naming the file, the manifest key or the object
//! at fault.

use std::path::{Path, PathBuf};

use crate::ingest::IngestError;

/// Why a manifest cannot be built into a package.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// A file cannot be read at all.
    #[error("{path}: cannot read it")]
    Read {
        /// The file.
        path: PathBuf,
        /// Why not.
        #[source]
        source: std::io::Error,
    },
    /// The manifest is not TOML of the manifest's shape, or a value is out of range.
    #[error("{path}: {problem}")]
    Manifest {
        /// The manifest.
        path: PathBuf,
        /// What is wrong, naming the key.
        problem: String,
    },
    /// A source file (elevation, imagery, mesh, photo) is not what the manifest says.
    #[error("{path}: {problem}")]
    Source {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
    /// A measured object cannot be built or placed.
    #[error("object {name:?}: {problem}")]
    Object {
        /// The object's name in the manifest.
        name: String,
        /// What is wrong with it.
        problem: String,
    },
    /// The manifest's parts do not make a world together (imagery off the terrain, layers
    /// that do not nest, a level that does not exist).
    #[error("{0}")]
    Invalid(String),
    /// An elevation source cannot be read.
    #[error(transparent)]
    Ingest(#[from] IngestError),
    /// The package cannot be written or read back.
    #[error(transparent)]
    Package(#[from] vanspr_world::package::PackageError),
}

impl BuildError {
    /// A problem of the manifest's content, in the manifest at `path`.
    pub(crate) fn in_manifest(self, path: &Path) -> Self {
        match self {
            BuildError::Invalid(problem) => BuildError::Manifest {
                path: path.to_path_buf(),
                problem,
            },
            other => other,
        }
    }

    /// This error, as the object `name`'s.
    pub(crate) fn for_object(self, name: &str) -> Self {
        BuildError::Object {
            name: name.to_string(),
            problem: self.to_string(),
        }
    }

    /// A problem of the file at `path`.
    pub(crate) fn source(path: &Path, problem: impl Into<String>) -> Self {
        BuildError::Source {
            path: path.to_path_buf(),
            problem: problem.into(),
        }
    }

    /// A file that cannot be read.
    pub(crate) fn read(path: &Path) -> impl FnOnce(std::io::Error) -> Self + '_ {
        move |source| BuildError::Read {
            path: path.to_path_buf(),
            source,
        }
    }
}

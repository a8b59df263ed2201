use std::fmt;
use std::path::{Path, PathBuf};

/// An error reading or writing a run log, with the file and (where it applies) the line.
///
/// Displays as `imu0/data.csv:1042: timestamp goes backwards (...)`, relative to the log folder
/// when the path lies inside it.
#[derive(Debug)]
pub struct Error {
    kind: ErrorKind,
    path: PathBuf,
    line: Option<u64>,
    message: String,
}

/// What went wrong.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ErrorKind {
    /// A required file or folder does not exist.
    MissingFile,
    /// The operating system refused a read or write.
    Io,
    /// A CSV header differs from the one the spec prescribes.
    Header,
    /// A field could not be parsed, or has the wrong number of columns.
    Parse,
    /// A number is NaN or infinite where a finite value is required.
    NotFinite,
    /// Timestamps go backwards, or repeat with different data.
    Timestamp,
    /// A value is outside its valid range, or contradicts another.
    Invalid,
    /// The file declares a format version this program does not read.
    Version,
}

impl Error {
    pub(crate) fn new(
        kind: ErrorKind,
        path: &Path,
        line: Option<u64>,
        message: impl Into<String>,
    ) -> Self {
        Self {
            kind,
            path: path.to_path_buf(),
            line,
            message: crate::problem::readable(message.into()),
        }
    }

    pub(crate) fn io(path: &Path, err: std::io::Error) -> Self {
        let kind = if err.kind() == std::io::ErrorKind::NotFound {
            ErrorKind::MissingFile
        } else {
            ErrorKind::Io
        };
        let message = match kind {
            ErrorKind::MissingFile => "file not found".to_string(),
            _ => err.to_string(),
        };
        Self::new(kind, path, None, message)
    }

    /// An error about a file found by a caller of this crate (an evaluation, say).
    pub fn from_message(path: &Path, message: impl Into<String>) -> Self {
        Self::new(ErrorKind::Invalid, path, None, message)
    }

    /// The kind of problem.
    pub fn kind(&self) -> ErrorKind {
        self.kind
    }

    /// The file the problem is in.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The 1-based line of the problem, where it is in a line of a text file.
    pub fn line(&self) -> Option<u64> {
        self.line
    }

    /// The message without the location.
    pub fn message(&self) -> &str {
        &self.message
    }
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(line) => write!(f, "{}:{}: {}", self.path.display(), line, self.message),
            None => write!(f, "{}: {}", self.path.display(), self.message),
        }
    }
}

impl std::error::Error for Error {}

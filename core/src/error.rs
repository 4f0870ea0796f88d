//! The error type of the core crate: every failure names the file, and where it applies the
//! line and field, so that a user can find the bad input.

use std::path::PathBuf;

/// Result alias for the core crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Everything that can go wrong in the core crate.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A line of an input file is malformed.
    #[error("{path}:{line}: field `{field}`: {message}")]
    Parse {
        /// The file concerned.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// Name of the offending field (column), or `header`/`row` for the whole line.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// An input file is well-formed line by line but unusable as a whole (empty, too short, ...).
    #[error("{path}: {message}")]
    Invalid {
        /// The file concerned.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A photo does not fit the camera given for it (another aspect ratio: rotated in its
    /// pixels, or cropped), so the camera's intrinsics cannot be scaled to it.
    #[error("{path}: {message}")]
    CameraMismatch {
        /// The photo concerned.
        path: PathBuf,
        /// What does not fit.
        message: String,
    },
    /// A configuration value is out of range.
    #[error("config: {0}")]
    Config(String),
    /// A neural-network model (or the ONNX Runtime library that runs it) is missing, unreadable,
    /// or produced outputs of the wrong shape.
    #[error("{path}: {message}")]
    Model {
        /// The model file (or runtime library) concerned.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// An OpenCV routine (geometric verification, ...) failed.
    #[error("opencv: {0}")]
    OpenCv(String),
}

impl Error {
    /// Shorthand for [`Error::Parse`].
    pub fn parse(
        path: impl Into<PathBuf>,
        line: usize,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Error::Parse {
            path: path.into(),
            line,
            field: field.into(),
            message: message.into(),
        }
    }

    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Error::Invalid {
            path: path.into(),
            message: message.into(),
        }
    }

    /// Shorthand for [`Error::Model`].
    pub fn model(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Error::Model {
            path: path.into(),
            message: message.into(),
        }
    }

    /// The file the error is about, for the variants that name one.
    pub fn path(&self) -> Option<&std::path::Path> {
        match self {
            Error::Io { path, .. }
            | Error::Parse { path, .. }
            | Error::Invalid { path, .. }
            | Error::Model { path, .. }
            | Error::CameraMismatch { path, .. } => Some(path),
            Error::Config(_) | Error::OpenCv(_) => None,
        }
    }

    /// Shorthand for [`Error::Io`].
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }
}

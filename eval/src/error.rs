//! The error type of the evaluation crate. Input problems name the file and, where it applies,
//! the line and field; evaluation problems name the estimate concerned.

use std::path::PathBuf;

/// Result alias for the evaluation crate.
pub type Result<T, E = EvalError> = std::result::Result<T, E>;

/// Everything that can go wrong while loading references and estimates, evaluating and
/// writing reports.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A core error: I/O, or a malformed line (file, line, field) of a core format.
    #[error(transparent)]
    Core(#[from] reloc_pdr_core::Error),
    /// A JSON file (humolire `keypoints.json`) is malformed or misses a field.
    #[error("{path}: field `{field}`: {message}")]
    Json {
        /// The file concerned.
        path: PathBuf,
        /// The JSON key concerned.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// The reference format could not be detected from the file's content.
    #[error("{path}: cannot detect the reference format ({message}); give --reference-format")]
    UnknownFormat {
        /// The file concerned.
        path: PathBuf,
        /// What was seen.
        message: String,
    },
    /// An estimate and the reference share no usable time span or too few pairs.
    #[error("estimate `{label}`: {message}")]
    NoOverlap {
        /// Label of the estimate.
        label: String,
        /// What is missing.
        message: String,
    },
    /// An alignment could not be computed (degenerate geometry, too few pairs).
    #[error("estimate `{label}`: alignment `{alignment}` failed: {message}")]
    Alignment {
        /// Label of the estimate.
        label: String,
        /// The alignment mode.
        alignment: String,
        /// What is wrong.
        message: String,
    },
    /// The time synchronisation found no acceleration spike.
    #[error("{path}: time sync: {message}")]
    Sync {
        /// The IMU file concerned.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// An option value is out of range or inconsistent.
    #[error("config: {0}")]
    Config(String),
    /// A plot could not be drawn.
    #[error("{path}: plot: {message}")]
    Plot {
        /// The output file concerned.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

impl EvalError {
    /// Shorthand for a core [`reloc_pdr_core::Error::Parse`] (file, 1-based line, field).
    pub fn parse(
        path: impl Into<PathBuf>,
        line: usize,
        field: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        EvalError::Core(reloc_pdr_core::Error::parse(path, line, field, message))
    }

    /// Shorthand for a core [`reloc_pdr_core::Error::Invalid`] (file unusable as a whole).
    pub fn invalid(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        EvalError::Core(reloc_pdr_core::Error::invalid(path, message))
    }

    /// Shorthand for a core [`reloc_pdr_core::Error::Io`].
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        EvalError::Core(reloc_pdr_core::Error::io(path, source))
    }
}

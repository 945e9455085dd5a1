//! The one error type of skyloc-dataset.

use skyloc_core::{Classify, ErrorKind};
use std::path::PathBuf;

/// Every failure skyloc-dataset reports.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading or writing a file failed, or a core routine rejected input.
    #[error(transparent)]
    Core(#[from] skyloc_core::Error),
    /// A parameter is out of its domain.
    #[error("invalid parameter: {0}")]
    InvalidParams(String),
    /// The input as a whole is unusable (no frames, CRS mismatch between
    /// map and cloud, map not overlapping the flights, an empty split).
    #[error("{}: {message}", path.display())]
    Input {
        /// The input file or folder concerned.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// An image could not be decoded or encoded.
    #[error("{}: {message}", path.display())]
    Image {
        /// The file concerned.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

impl Error {
    /// An [`Error::InvalidParams`].
    pub fn params(message: impl Into<String>) -> Self {
        Self::InvalidParams(message.into())
    }

    /// An [`Error::Input`] on `path`.
    pub fn input(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Self::Input {
            path: path.into(),
            message: message.into(),
        }
    }
}

/// `Result` with [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

/// A per-frame problem: the frame is skipped and the warning reported in
/// the build manifest.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
pub struct Warning {
    /// The frame (or file) concerned.
    pub frame: String,
    /// The stage that raised it (`"input"`, `"footprint"`, `"pairing"`, ...).
    pub stage: String,
    /// What happened.
    pub message: String,
}

impl Classify for Error {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Core(e) => e.kind(),
            Self::InvalidParams(_) | Self::Input { .. } | Self::Image { .. } => ErrorKind::BadInput,
        }
    }
}

//! The one error type of skyloc-sim.

use skyloc_core::{Classify, ErrorKind};
use std::path::PathBuf;

/// Every failure skyloc-sim reports.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Reading or writing a file failed, or a core routine rejected input.
    #[error(transparent)]
    Core(#[from] skyloc_core::Error),
    /// A parameter is out of its domain.
    #[error("invalid parameter: {0}")]
    InvalidParams(String),
    /// The scene inputs do not fit together (CRS mismatch, no overlap, no
    /// valid elevation).
    #[error("scene: {0}")]
    Scene(String),
    /// One frame cannot be rendered (camera below ground, outside the map);
    /// flight writers skip such frames and report why.
    #[error("frame {frame}: {reason}")]
    Frame {
        /// The frame's name or index.
        frame: String,
        /// Why it was skipped.
        reason: String,
    },
    /// An image could not be encoded or decoded.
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
}

/// `Result` with [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

impl Classify for Error {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Core(e) => e.kind(),
            Self::InvalidParams(_) | Self::Scene(_) | Self::Frame { .. } | Self::Image { .. } => {
                ErrorKind::BadInput
            }
        }
    }
}

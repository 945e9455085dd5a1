//! The one error type of skyloc-report.

use skyloc_core::{Classify, ErrorKind};
use std::path::PathBuf;

/// Everything that can go wrong in skyloc-report.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A picture could not be read, decoded or encoded.
    #[error("{path}: {reason}")]
    Image {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// An atomic write failed.
    #[error(transparent)]
    Core(#[from] skyloc_core::Error),
    /// A Rerun recording could not be written.
    #[error("{path}: {reason}")]
    Rerun {
        /// The `.rrd` file.
        path: PathBuf,
        /// What went wrong.
        reason: String,
    },
    /// A document or figure is malformed (a table row of the wrong width,
    /// an empty figure, a degenerate extent).
    #[error("{what}: {reason}")]
    Invalid {
        /// The element.
        what: &'static str,
        /// What is wrong.
        reason: String,
    },
}

impl Error {
    /// A malformed element.
    pub fn invalid(what: &'static str, reason: impl Into<String>) -> Self {
        Self::Invalid {
            what,
            reason: reason.into(),
        }
    }
}

/// `Result` with [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

impl Classify for Error {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Core(e) => e.kind(),
            Self::Image { .. } | Self::Invalid { .. } => ErrorKind::BadInput,
            Self::Rerun { .. } => ErrorKind::Internal,
        }
    }
}

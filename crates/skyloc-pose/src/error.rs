//! The one error type of skyloc-pose.

use skyloc_core::{Classify, ErrorKind, io_kind};
use std::path::PathBuf;

/// Everything that can go wrong in skyloc-pose.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The network engine (graph, ONNX, inference, training) failed.
    #[error(transparent)]
    Nn(#[from] skyloc_nn::Error),
    /// The feature backbone or retrieval failed.
    #[error(transparent)]
    Features(#[from] skyloc_features::Error),
    /// Low-light enhancement failed.
    #[error(transparent)]
    Enhance(#[from] skyloc_enhance::Error),
    /// Matching or PnP failed on its inputs.
    #[error(transparent)]
    Match(#[from] skyloc_match::Error),
    /// Registration failed.
    #[error(transparent)]
    Icp(#[from] skyloc_icp::Error),
    /// Core I/O (flights, rasters, atomic writes) failed.
    #[error(transparent)]
    Core(#[from] skyloc_core::Error),
    /// The evaluation failed.
    #[error(transparent)]
    Metrics(#[from] skyloc_metrics::Error),
    /// A file or folder could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// An input file is missing, corrupt, or unusable.
    #[error("{path}: {reason}")]
    Input {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A parameter or argument is out of its domain.
    #[error("{name}: {reason}")]
    Param {
        /// The parameter.
        name: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// Training failed (a candle error, a bad batch).
    #[error("training: {0}")]
    Train(String),
}

impl Error {
    /// A training error from any displayable cause (candle errors).
    pub fn train(e: impl std::fmt::Display) -> Self {
        Self::Train(e.to_string())
    }

    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }

    /// A bad input file.
    pub fn input(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Self::Input {
            path: path.into(),
            reason: reason.into(),
        }
    }

    /// A parameter out of its domain.
    pub fn param(name: &'static str, reason: impl Into<String>) -> Self {
        Self::Param {
            name,
            reason: reason.into(),
        }
    }
}

/// Result with [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

impl Classify for Error {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Nn(e) => e.kind(),
            Self::Features(e) => e.kind(),
            Self::Enhance(e) => e.kind(),
            Self::Match(e) => e.kind(),
            Self::Icp(e) => e.kind(),
            Self::Core(e) => e.kind(),
            Self::Metrics(e) => e.kind(),
            Self::Io { source, .. } => io_kind(source),
            Self::Input { .. } | Self::Param { .. } => ErrorKind::BadInput,
            Self::Train(_) => ErrorKind::Internal,
        }
    }
}

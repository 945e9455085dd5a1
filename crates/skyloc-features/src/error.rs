//! The one error type of skyloc-features.

use skyloc_core::{Classify, ErrorKind, io_kind};
use std::path::PathBuf;

/// Everything that can go wrong in skyloc-features.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The network engine (graph, ONNX, inference, training) failed.
    #[error(transparent)]
    Nn(#[from] skyloc_nn::Error),
    /// A dataset file (pair JSON) is unreadable or malformed.
    #[error(transparent)]
    Dataset(#[from] skyloc_dataset::Error),
    /// Core I/O (atomic writes, rasters) failed.
    #[error(transparent)]
    Core(#[from] skyloc_core::Error),
    /// The retrieval evaluation failed.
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
    /// An image file is missing, corrupt, or has an unusable size.
    #[error("{path}: {reason}")]
    Image {
        /// The image file.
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
    /// A graph is inconsistent (a node or parameter missing or misshapen).
    #[error("graph {graph}: {reason}")]
    Graph {
        /// The graph name.
        graph: String,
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

    /// An image error on `path`.
    pub fn image(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Self::Image {
            path: path.into(),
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
            Self::Dataset(e) => e.kind(),
            Self::Core(e) => e.kind(),
            Self::Metrics(e) => e.kind(),
            Self::Io { source, .. } => io_kind(source),
            Self::Image { .. } | Self::Param { .. } => ErrorKind::BadInput,
            Self::Graph { .. } | Self::Train(_) => ErrorKind::Internal,
        }
    }
}

//! The one error type of skyloc-enhance.

use skyloc_core::{Classify, ErrorKind, io_kind};
use std::path::PathBuf;

/// Everything that can go wrong in skyloc-enhance.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The network engine failed (model file, contract, inference, training).
    #[error(transparent)]
    Nn(#[from] skyloc_nn::Error),
    /// The simulator failed while making training or evaluation data.
    #[cfg(feature = "train")]
    #[error(transparent)]
    Sim(#[from] skyloc_sim::Error),
    /// A core routine (file I/O) failed.
    #[error(transparent)]
    Core(#[from] skyloc_core::Error),
    /// An image metric failed.
    #[error(transparent)]
    Metrics(#[from] skyloc_metrics::Error),
    /// An image file cannot be read or written (unsupported, corrupt).
    #[error("{}: {reason}", path.display())]
    Image {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A parameter is out of its domain.
    #[error("invalid parameter {name}: {reason}")]
    Param {
        /// The parameter.
        name: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A model does not fit the enhancer (wrong task, channels, outputs).
    #[error("model {model}: {reason}")]
    Model {
        /// The model name or file.
        model: String,
        /// What is wrong.
        reason: String,
    },
}

/// `Result` with the skyloc-enhance [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// A parameter error.
    pub fn param(name: &'static str, reason: impl Into<String>) -> Self {
        Self::Param {
            name,
            reason: reason.into(),
        }
    }

    /// An image error naming the file.
    pub fn image(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Self::Image {
            path: path.into(),
            reason: reason.into(),
        }
    }

    /// A candle error during training or loss computation.
    pub fn train(e: impl std::fmt::Display) -> Self {
        Self::Nn(skyloc_nn::Error::train(e))
    }
}

impl Classify for Error {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Nn(e) => e.kind(),
            #[cfg(feature = "train")]
            Self::Sim(e) => e.kind(),
            Self::Core(e) => e.kind(),
            Self::Metrics(e) => e.kind(),
            Self::Io { source, .. } => io_kind(source),
            Self::Image { .. } | Self::Param { .. } | Self::Model { .. } => ErrorKind::BadInput,
        }
    }
}

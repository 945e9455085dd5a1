//! The one error type of skyloc-nn.

use skyloc_core::{Classify, ErrorKind, io_kind};
use std::path::PathBuf;

/// Everything that can go wrong in skyloc-nn.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A model file is not a valid ONNX model, or not one of ours.
    #[error("{path}: not a usable model: {reason}")]
    Model {
        /// The model file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// An input does not match the model's I/O contract.
    #[error("model {model}: input {input}: {reason}")]
    Input {
        /// The model (file name or graph name).
        model: String,
        /// The input name.
        input: String,
        /// What is wrong (expected vs got).
        reason: String,
    },
    /// A graph is inconsistent (unknown value, missing parameter, bad shape).
    #[error("graph {graph}: {reason}")]
    Graph {
        /// The graph name.
        graph: String,
        /// What is wrong.
        reason: String,
    },
    /// The ONNX Runtime library could not be found or loaded.
    #[error("ONNX Runtime: {0}")]
    OnnxRuntime(String),
    /// The inference engine failed while running a model.
    #[error("inference ({backend}): {reason}")]
    Inference {
        /// "tract" or "onnxruntime".
        backend: &'static str,
        /// The engine's message.
        reason: String,
    },
    /// Training failed (a candle error, a non-finite loss, bad config).
    #[error("training: {0}")]
    Train(String),
    /// A checkpoint or state file is corrupt or belongs to another run.
    #[error("{path}: bad checkpoint: {reason}")]
    Checkpoint {
        /// The checkpoint file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A parameter is out of its domain.
    #[error("invalid parameter {name}: {reason}")]
    Param {
        /// The parameter.
        name: &'static str,
        /// What is wrong.
        reason: String,
    },
}

/// `Result` with the skyloc-nn [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }

    /// A training error from anything printable (candle errors included).
    pub fn train(e: impl std::fmt::Display) -> Self {
        Self::Train(e.to_string())
    }
}

impl Classify for Error {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Io { source, .. } => io_kind(source),
            Self::Model { .. }
            | Self::Input { .. }
            | Self::Inference { .. }
            | Self::Checkpoint { .. }
            | Self::Param { .. } => ErrorKind::BadInput,
            // The ONNX Runtime library is missing or failed to start.
            Self::OnnxRuntime(_) => ErrorKind::Environment,
            Self::Graph { .. } | Self::Train(_) => ErrorKind::Internal,
        }
    }
}

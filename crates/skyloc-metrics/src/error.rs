//! The crate's error type.

use skyloc_core::{Classify, ErrorKind, io_kind};
use std::path::PathBuf;

/// Everything that can go wrong in skyloc-metrics.
///
/// Errors about input files name the file and, where it applies, the
/// 1-based line (text files) or the byte offset (binary files).
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error.
        source: std::io::Error,
    },
    /// A text file has a bad line (malformed, unknown name, duplicate, bad value).
    #[error("{path}:{line}: {message}")]
    Line {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A binary or JSON file is malformed.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong (with the byte offset or JSON record where known).
        message: String,
    },
    /// In-memory input is inconsistent (sizes, NaN, empty sets, unknown indices).
    #[error("invalid input: {0}")]
    Invalid(String),
}

/// `Result` with this crate's [`Error`].
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// An [`Error::Invalid`] from anything printable.
    pub(crate) fn invalid(msg: impl Into<String>) -> Self {
        Error::Invalid(msg.into())
    }

    /// An [`Error::Line`].
    pub(crate) fn line(path: &std::path::Path, line: usize, msg: impl Into<String>) -> Self {
        Error::Line {
            path: path.to_path_buf(),
            line,
            message: msg.into(),
        }
    }

    /// An [`Error::File`].
    pub(crate) fn file(path: &std::path::Path, msg: impl Into<String>) -> Self {
        Error::File {
            path: path.to_path_buf(),
            message: msg.into(),
        }
    }
}

/// Reads a whole file, naming it in the error.
pub(crate) fn read_bytes(path: &std::path::Path) -> Result<Vec<u8>> {
    skyloc_core::fsutil::read_regular(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Reads a whole UTF-8 text file, naming it in the error.
pub(crate) fn read_text(path: &std::path::Path) -> Result<String> {
    let bytes = read_bytes(path)?;
    String::from_utf8(bytes).map_err(|e| {
        Error::file(
            path,
            format!("not UTF-8 text (byte {})", e.utf8_error().valid_up_to()),
        )
    })
}

impl Classify for Error {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Io { source, .. } => io_kind(source),
            Self::Line { .. } | Self::File { .. } | Self::Invalid(_) => ErrorKind::BadInput,
        }
    }
}

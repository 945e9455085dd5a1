//! The one error type of skyloc-core.

use std::fmt;
use std::path::{Path, PathBuf};

/// Result alias used throughout skyloc-core.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Where in a file a problem was found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Location {
    /// Byte offset from the start of the file.
    Byte(u64),
    /// 1-based line number (text formats).
    Line(u64),
    /// The problem concerns the file as a whole (e.g. a missing header key).
    File,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Byte(b) => write!(f, "byte {b}"),
            Self::Line(l) => write!(f, "line {l}"),
            Self::File => f.write_str("file"),
        }
    }
}

/// A format error found while parsing bytes, before the file name is known.
///
/// Parsers that work on in-memory buffers return this; the file-level reader
/// attaches the path with [`ParseError::in_file`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParseError {
    /// Where the problem is.
    pub at: Location,
    /// What is wrong, in words.
    pub message: String,
}

impl ParseError {
    /// A new parse error at `at`.
    pub fn new(at: Location, message: impl Into<String>) -> Self {
        Self {
            at,
            message: message.into(),
        }
    }

    /// Attach the file name, making a full [`Error`].
    pub fn in_file(self, path: impl Into<PathBuf>) -> Error {
        Error::Parse {
            path: path.into(),
            at: self.at,
            message: self.message,
        }
    }
}

impl fmt::Display for ParseError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.at, self.message)
    }
}

impl std::error::Error for ParseError {}

/// Who can fix a failure: the user (bad input), the machine's operator (the
/// environment), or the developers. Every skyloc error type says which of
/// these it is through [`Classify`]; the CLI exits 2 for
/// [`ErrorKind::BadInput`] and 1 for the others.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// An input is wrong: a file's contents, a missing or special input
    /// path, an argument out of its domain, an unsupported feature of a
    /// file. Running again with the same inputs fails the same way.
    BadInput,
    /// The environment failed: the disk is full or read-only, memory ran
    /// out, a call was interrupted or timed out. The inputs may be fine.
    Environment,
    /// Anything else: a numerical failure, a training run that diverged, a
    /// defect.
    Internal,
}

/// What kind of failure an error is (implemented by every skyloc error
/// type; wrappers of another crate's error delegate to it).
pub trait Classify {
    /// The kind of this failure.
    fn kind(&self) -> ErrorKind;

    /// Whether the failure is the input's fault (exit code 2 in the CLI).
    fn is_bad_input(&self) -> bool {
        self.kind() == ErrorKind::BadInput
    }
}

/// The kind of an operating-system error: a missing, unreadable or
/// malformed input (or output path) is bad input; a full or read-only disk,
/// exhausted memory, an interrupted or timed-out call is the environment.
pub fn io_kind(e: &std::io::Error) -> ErrorKind {
    use std::io::ErrorKind as K;
    match e.kind() {
        K::StorageFull
        | K::QuotaExceeded
        | K::ReadOnlyFilesystem
        | K::OutOfMemory
        | K::Interrupted
        | K::TimedOut
        | K::WouldBlock
        | K::WriteZero
        | K::BrokenPipe
        | K::ResourceBusy
        | K::ExecutableFileBusy
        | K::Deadlock
        | K::StaleNetworkFileHandle
        | K::ConnectionRefused
        | K::ConnectionReset
        | K::ConnectionAborted
        | K::NotConnected
        | K::HostUnreachable
        | K::NetworkUnreachable
        | K::NetworkDown => ErrorKind::Environment,
        // Missing, unreadable, special or malformed inputs (and kinds the
        // standard library has not named yet, such as a symbolic-link loop).
        _ => ErrorKind::BadInput,
    }
}

/// Every failure skyloc-core reports.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The operating system failed to read or write a file.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A file's contents are malformed.
    #[error("{}: {at}: {message}", path.display())]
    Parse {
        /// The file concerned.
        path: PathBuf,
        /// Where in the file.
        at: Location,
        /// What is wrong.
        message: String,
    },
    /// A file is well formed but uses a feature skyloc does not support.
    #[error("{}: unsupported: {what}", path.display())]
    Unsupported {
        /// The file concerned.
        path: PathBuf,
        /// The unsupported feature.
        what: String,
    },
    /// A function argument is out of its domain (not about a file).
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
}

impl Error {
    /// An I/O error on `path`.
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.as_ref().to_path_buf(),
            source,
        }
    }

    /// An unsupported-feature error on `path`.
    pub fn unsupported(path: impl AsRef<Path>, what: impl Into<String>) -> Self {
        Self::Unsupported {
            path: path.as_ref().to_path_buf(),
            what: what.into(),
        }
    }

    /// A parse error on `path` at `at`.
    pub fn parse(path: impl AsRef<Path>, at: Location, message: impl Into<String>) -> Self {
        Self::Parse {
            path: path.as_ref().to_path_buf(),
            at,
            message: message.into(),
        }
    }

    /// An invalid-argument error.
    pub fn invalid(message: impl Into<String>) -> Self {
        Self::InvalidArgument(message.into())
    }
}

impl Classify for Error {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Io { source, .. } => io_kind(source),
            Self::Parse { .. } | Self::Unsupported { .. } | Self::InvalidArgument(_) => {
                ErrorKind::BadInput
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Linux's "too many levels of symbolic links".
    const ELOOP: i32 = 40;

    #[test]
    fn a_full_disk_is_the_environment_and_a_missing_file_bad_input() {
        let io = |k| Error::io("out.ply", std::io::Error::from(k));
        assert_eq!(
            io(std::io::ErrorKind::StorageFull).kind(),
            ErrorKind::Environment
        );
        assert_eq!(
            io(std::io::ErrorKind::ReadOnlyFilesystem).kind(),
            ErrorKind::Environment
        );
        assert_eq!(
            io(std::io::ErrorKind::OutOfMemory).kind(),
            ErrorKind::Environment
        );
        assert!(io(std::io::ErrorKind::NotFound).is_bad_input());
        assert!(io(std::io::ErrorKind::UnexpectedEof).is_bad_input());
        let looped = std::io::Error::from_raw_os_error(ELOOP);
        assert!(Error::io("a.pcd", looped).is_bad_input());
        assert!(Error::parse("x.pcd", Location::Line(3), "no FIELDS").is_bad_input());
        assert!(Error::unsupported("x.las", "point format 11").is_bad_input());
        assert!(Error::invalid("k must be positive").is_bad_input());
    }

    #[test]
    fn messages_name_file_and_location() {
        let e = ParseError::new(Location::Byte(42), "bad magic").in_file("a/b.ply");
        assert_eq!(e.to_string(), "a/b.ply: byte 42: bad magic");
        let e = Error::parse("x.pcd", Location::Line(3), "no FIELDS");
        assert_eq!(e.to_string(), "x.pcd: line 3: no FIELDS");
    }
}

//! The one error type of skyloc-match.

use skyloc_core::{Classify, ErrorKind};
/// Result alias used throughout skyloc-match.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Every failure skyloc-match reports as an error.
///
/// A frame that cannot be localised (too few matches, a degenerate inlier
/// set) is not an error: [`locate`](crate::locate) returns a
/// [`LocateResult`](crate::LocateResult) whose status says why.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A parameter or an input is out of its valid range.
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// An error from skyloc-core (files, rasters, cameras).
    #[error(transparent)]
    Core(#[from] skyloc_core::Error),
    /// An error from skyloc-nn (a learned detector's model file).
    #[cfg(feature = "learned")]
    #[error(transparent)]
    Nn(#[from] skyloc_nn::Error),
}

impl Error {
    /// An [`Error::InvalidInput`] with the given message.
    pub fn input(message: impl Into<String>) -> Self {
        Self::InvalidInput(message.into())
    }
}

impl Classify for Error {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Core(e) => e.kind(),
            #[cfg(feature = "learned")]
            Self::Nn(e) => e.kind(),
            Self::InvalidInput(_) => ErrorKind::BadInput,
        }
    }
}

//! The one error type of skyloc-icp.

use skyloc_core::{Classify, ErrorKind};
/// Result alias used throughout skyloc-icp.
pub type Result<T, E = Error> = std::result::Result<T, E>;

/// Every failure skyloc-icp reports.
///
/// Problems found *during* an iteration (no correspondences left, a
/// degenerate linear system) are not errors: they end the registration and
/// are reported in [`IcpResult`](crate::IcpResult) with `converged == false`.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A cloud has too few usable (finite) points for the operation.
    #[error("{what}: {count} usable points, at least {needed} needed")]
    TooFewPoints {
        /// Which cloud ("source", "target", ...).
        what: &'static str,
        /// Usable points found.
        count: usize,
        /// Points needed.
        needed: usize,
    },
    /// A parameter is out of its valid range.
    #[error("invalid parameter: {0}")]
    InvalidParameter(String),
    /// The geometry does not determine the transform (collinear points,
    /// all points equal, ...).
    #[error("degenerate geometry: {0}")]
    Degenerate(String),
    /// An error from skyloc-core (e.g. building a `Sim3`).
    #[error(transparent)]
    Core(#[from] skyloc_core::Error),
}

impl Error {
    /// An [`Error::InvalidParameter`] with the given message.
    pub fn param(message: impl Into<String>) -> Self {
        Self::InvalidParameter(message.into())
    }
}

impl Classify for Error {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Core(e) => e.kind(),
            // Too few points or degenerate geometry is a property of the
            // clouds given.
            Self::TooFewPoints { .. } | Self::InvalidParameter(_) | Self::Degenerate(_) => {
                ErrorKind::BadInput
            }
        }
    }
}

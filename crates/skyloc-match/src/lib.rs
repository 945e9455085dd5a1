//! # skyloc-match
//!
//! Camera-only fine localisation of a drone frame against a georeferenced
//! map picture (an orthophoto) and its elevation (a DSM, or a constant
//! ground height):
//!
//! 1. [`sift`]: scale- and rotation-invariant keypoints and RootSIFT
//!    descriptors, deterministic and built in (no model files);
//! 2. [`matcher`]: nearest neighbours with Lowe's ratio test and a mutual
//!    check, optionally guided (a prior's search radius);
//! 3. [`locate`]: map keypoints lifted to 3D through the map's
//!    georeference and elevation; frame keypoints undistorted (Brown k1,
//!    k2);
//! 4. [`pnp`]: P3P in a locally optimised MSAC, Levenberg-Marquardt with a
//!    Huber kernel, the pose's covariance, and a named [`Failure`] instead
//!    of a wrong pose.
//!
//! Poses follow `docs/CONVENTIONS.md`: world to camera, camera x right,
//! y down, z forward; the world is the map's CRS (x, y as the map, z its
//! elevation's unit). A map in feet gives a pose in feet.
#![deny(missing_docs)]

pub mod detector;
pub mod error;
pub mod gray;
#[cfg(feature = "learned")]
pub mod learned;
pub mod locate;
pub mod matcher;
pub mod pnp;
pub mod sift;
pub mod testing;

pub use detector::Detector;
pub use error::{Error, Result};
pub use locate::{
    Consistency, Correspondence, Elevation, Failure, LocateParams, LocateResult, MapImage,
    MapParams, Prior, frame_features, frame_features_with, locate, locate_features, locate_with,
};
pub use matcher::{Match, MatchParams, match_features, match_features_guided};
pub use pnp::{MinimalSolver, RansacParams, p3p};
pub use sift::{DESCRIPTOR_LEN, Features, Keypoint, SiftParams};

//! # skyloc-icp
//!
//! Point-cloud registration for aligning maps of different vehicles (LiDAR
//! scans, sparse monocular-SLAM maps with unknown scale) into one frame.
//!
//! ## Frames
//!
//! Every transform maps **source-frame points into the target frame**:
//! `y = s R x + t` (a [`Sim3`](skyloc_core::pose::Sim3); `s = 1` for rigid
//! registration). The 4 x 4 matrix of a result is `[[s R, t], [0, 0, 0, 1]]`,
//! row-major. Units are those of the clouds (metres for metric maps).
//!
//! ## Pieces
//!
//! * [`KdTree`]: built once, reused; bounded nearest, k-NN and radius
//!   queries.
//! * [`preprocess`]: dropping NaN / inf (and optionally exact-zero) points,
//!   deterministic voxel-grid downsampling, Morton ordering, normals and
//!   GICP covariances from k neighbours.
//! * [`Target`]: a cloud prepared once (centred, indexed, with normals /
//!   covariances) and reused across registrations.
//! * [`register`] / [`register_prepared`]: point-to-point (closed-form
//!   Umeyama), point-to-plane and GICP (Gauss-Newton), rigid or Sim(3),
//!   robust kernels, stopping criteria reported in [`IcpResult`].
//! * [`register_multiscale`]: coarse-to-fine over a voxel pyramid.
//! * [`global`]: FPFH features + seeded RANSAC for an unknown initial pose,
//!   followed by ICP refinement.
//! * [`merge`]: transforming a cloud and merging two clouds into one frame.
//!
//! ## Determinism
//!
//! Parallel work (rayon) is split into fixed chunks whose partial sums are
//! added in chunk order, so results and iteration counts are bit-identical
//! on any number of threads. RANSAC uses a seeded generator.
#![deny(missing_docs)]
// `!(x > 0.0)` is used on purpose: unlike `x <= 0.0` it also rejects NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod error;
pub mod global;
mod icp;
pub mod kdtree;
pub mod merge;
mod multiscale;
pub mod preprocess;
pub mod rng;
pub mod synthetic;
mod target;

pub use error::{Error, Result};
pub use icp::{
    DEGENERACY_RATIO, IcpParams, IcpResult, IterationTrace, Method, REDUCTION_CHUNK, RobustKernel,
    StopReason, evaluate, register, register_prepared,
};
pub use kdtree::{KdTree, Neighbor};
pub use multiscale::{MultiscaleResult, PyramidLevel, register_multiscale};
/// The transform types of skyloc-icp's API (owned by skyloc-core), so that a
/// project can depend on skyloc-icp alone.
pub use skyloc_core::pose::{Quat, Sim3};
pub use target::{DEFAULT_K_NEIGHBORS, Target, TargetOptions};

#[cfg(test)]
mod tests;

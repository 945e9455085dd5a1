//! # skyloc-sim
//!
//! Drone flights rendered from maps, with exact ground truth, so that every
//! skyloc stage can be trained, run and tested without anyone's dataset.
//!
//! * [`scene`]: the [`Scene`](scene::Scene) contract (colour, elevation and
//!   land-cover labels sampled on demand), [`procedural`] landscapes (the
//!   built-in default, seeded, generated in tiles) and [`real`] scenes from
//!   an ortho raster plus a DSM or point cloud.
//! * [`trajectory`]: lawn-mower surveys, waypoints and GTA-UAV-like random
//!   sampling, with noisy GNSS/IMU priors.
//! * [`render`]: perspective RGB, depth and labels of the textured height
//!   field with occlusion; visible-surface clouds; [`lidar`] scans.
//! * [`degrade`]: low light, MMGEO robustness cases, motion blur, haze;
//!   [`caption`]: template captions from scene semantics.
//! * [`output`]: writes a flight folder (`docs/FLIGHT_FORMAT.md`).
//!
//! ## Frames
//!
//! Scenes live in a horizontal map frame: x east, y north, z up, metres (the
//! ortho's projected CRS for real scenes, a local frame for procedural
//! ones). Poses are world-to-camera (`x_cam = R x_world + t`), camera frame
//! x right, y down, z forward; images use the pixel-corner convention of
//! `skyloc_core::camera`. Depth is z along the optical axis in metres.
#![deny(missing_docs)]

pub mod cache;
pub mod caption;
pub mod degrade;
pub mod error;
pub mod lidar;
pub mod output;
pub mod procedural;
pub mod real;
pub mod render;
pub mod scene;
pub mod trajectory;

pub use error::{Error, Result};

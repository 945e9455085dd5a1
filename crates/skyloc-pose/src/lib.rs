//! skyloc-pose: 6-DoF pose regression on EffiVGG feature maps with
//! multi-level fusion and channel attention, trained with a geometric
//! consistency loss, and the coarse-to-fine `localize` pipeline
//! (enhance -> retrieve -> regress -> ICP refine).
//!
//! - [`model`]: the head graph, the deployed model (shipped backbone +
//!   head in one ONNX), the output conventions.
//! - [`data`]: pose samples from flight folders, preprocessing,
//!   augmentations.
//! - `train` (feature `train`): `skyloc train pose`. Without it the crate
//!   is inference only (no candle, no simulator).
//! - [`regress`]: running a deployed model.
//! - [`localize`]: the per-frame pipeline with its failure reasons.
//! - [`resume`]: the checkpoint a long localisation run resumes from.
//! - [`eval`]: RMSE / max / std tables and 6-DoF threshold accuracy.
//! - [`views`]: the rendered-view database and its position estimate.
//! - [`builtin`]: the shipped model.
//!
//! # Frames
//!
//! Poses are **world-to-camera** (`x_cam = R x_world + t`), quaternions
//! scalar first `(w, x, y, z)` with `w >= 0` after canonicalisation; the
//! world is the map frame of the flight/dataset (x east, y north, z up,
//! metres); the camera is x right, y down, z forward. The network
//! regresses the camera centre `C = -R^T t` (normalised per axis) and the
//! rotation. `docs/CONVENTIONS.md` defines them for the workspace.
#![deny(missing_docs)]

pub mod builtin;
pub mod data;
pub mod error;
pub mod eval;
pub mod fine;
pub mod localize;

pub mod model;
pub mod regress;
pub mod resume;
#[cfg(feature = "train")]
pub mod train;
pub mod views;

pub use error::{Error, Result};

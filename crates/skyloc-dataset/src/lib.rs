//! # skyloc-dataset
//!
//! Builds multimodal drone-to-satellite geo-localisation datasets that the
//! GTA-UAV / Game4Loc / MMGEO PyTorch code reads unchanged (the contract is
//! `../shared/docs/spec-dataset.md`; our decisions are in
//! `docs/DATASET.md`).
//!
//! Stages: [`tiles`] (multi-zoom map tiles: GTA-UAV, UAV-VisLoc and Web
//! Mercator schemes), [`footprint`] (GTA-UAV formula and exact camera
//! rays), [`pairing`] (convex-polygon IoU, positives above 0.39,
//! semi-positives above 0.14), [`cloud`] (frustum crop and deterministic
//! sampling), [`depth`]
//! (top-down splats), [`splits`], the pair-file JSON in [`gta`], input
//! converters in [`inputs`] and the resumable, sharded pipeline in
//! [`build`].
//!
//! ## Frames
//!
//! Input flights use the flight-folder world frame (map CRS, x east, y
//! north, z up, metres; poses world-to-camera). Pair files use the "loc"
//! frame of the reference: for GTA-UAV inputs the 0.45 "metre" frame of the
//! game mosaic; for our own maps, metres from the map's top-left corner with
//! y pointing **south** (so tile indices and locations grow together).
#![deny(missing_docs)]

pub mod build;
pub mod cloud;
pub mod depth;
pub mod error;
pub mod footprint;
pub mod gta;
pub mod inputs;
pub mod layout;
pub mod pairing;
pub mod splits;
pub mod tiles;

pub use error::{Error, Result};

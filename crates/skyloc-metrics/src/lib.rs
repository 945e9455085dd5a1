//! # skyloc-metrics
//!
//! Every localisation metric the field publishes, computed exactly as the
//! reference benchmarks' code computes them (see `docs/spec-metrics.md`):
//!
//! * [`retrieval`]: drone-to-satellite retrieval (Recall@K, Recall@top1%
//!   in both variants, AP in the GTA-UAV and University-1652 forms,
//!   SDM@K, Dis@K, accuracy vs distance, per-group breakdowns) with a
//!   blocked-GEMM streaming engine that never materialises the score
//!   matrix;
//! * [`pose`]: 6-DoF localisation recall per threshold and condition;
//! * [`stats`]: error statistics, ATE (Umeyama SE(3)/Sim(3)), RPE;
//! * [`image`]: PSNR, SSIM, no-reference SNR;
//! * [`rig`]: two-camera rig fusion, the sequence variant, the seed simulation;
//! * [`rank`]: Copeland / Borda leaderboard rankings with a balance tie-break;
//! * [`report`]: Markdown tables in the published layouts;
//! * [`plot`]: recall@K, accuracy-vs-distance and CDF line plots as SVG or
//!   an RGB raster (PNG);
//! * [`colmap`]: COLMAP `images.txt` and kapture trajectory readers.
//!
//! All result structs derive `serde::Serialize` and `schemars::JsonSchema`:
//! `skyloc eval schema <command>` prints the schema of a report, and the
//! published copies are `docs/schemas/eval-*.schema.json` (a test keeps them
//! current and validates every report the tests produce against them).
//! Non-finite numbers (a missing frame's infinite error, the median of
//! nothing) are `null` in JSON and declared nullable in the schemas.
//!
//! Frames and units: retrieval distances are in the unit of the location
//! frame (GTA-UAV metres, `drone_loc_x_y`), or WGS-84 geodesic metres
//! between `[lon, lat]` degrees ([`retrieval::GeodesicDistance`],
//! UAV-VisLoc); poses are world-to-camera with scalar-first quaternions
//! (docs/CONVENTIONS.md), position errors in metres, rotation errors in
//! degrees. docs/METRICS.md documents every convention and command.
#![deny(missing_docs)]

pub mod error;
pub mod report;
pub mod retrieval;

pub use error::{Error, Result};
pub mod colmap;
pub mod image;
pub mod plot;
pub mod pose;
pub mod rank;
pub mod rig;
pub mod stats;

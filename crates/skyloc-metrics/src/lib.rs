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
//! * [`report`]: Markdown tables in the published layouts.
//!
//! All result structs derive `serde::Serialize` for `--json` output.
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

//! skyloc-enhance: low-light image enhancement.
//!
//! - [`model`]: the pyramid attention network as a [`skyloc_nn::Graph`].
//! - [`frame`]: the float image type, 8/16-bit grey/RGB file I/O.
//! - [`enhance`]: the [`Enhancer`] (gating, strength, padding, tiling) and
//!   the shipped model ([`Enhancer::builtin`]).
//! - [`baseline`]: adaptive and fixed gamma, CLAHE.
//! - `data`, `loss`, `train` (feature `train`): paired synthetic low-light
//!   data from skyloc-sim, the L1 + SSIM + gradient loss, the training run.
//! - `eval` (feature `train`): PSNR / SSIM of identity, the baselines and
//!   the model on a held-out scene; no-reference SNR on real photos.
//!
//! Without the `train` feature the crate is inference only: no candle, no
//! simulator.
#![deny(missing_docs)]

pub mod baseline;
#[cfg(feature = "train")]
pub mod data;
pub mod enhance;
pub mod error;
#[cfg(feature = "train")]
pub mod eval;
pub mod frame;
#[cfg(feature = "train")]
pub mod loss;
pub mod model;
#[cfg(feature = "train")]
pub mod train;

pub use enhance::{EnhanceParams, EnhanceReport, Enhancer};
pub use error::{Error, Result};
pub use frame::Frame;

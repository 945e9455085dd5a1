//! skyloc-features: EffiVGG descriptors for drone-to-satellite retrieval.
//!
//! - [`model`]: the EffiVGG graph (training-time multi-branch RepVGG blocks
//!   with spatial attention) and its re-parameterisation into a deploy graph.
//! - [`sampler`]: the mutually exclusive batch sampler.
//! - [`retrieve`]: image preprocessing and top-K retrieval.
//! - [`loss`] (candle): weighted InfoNCE and CLDP.
//! - [`data`]: a skyloc-dataset folder (drone frames, tiles, pair JSONs)
//!   in memory.
//! - [`night`]: low-light renders of drone frames (training augmentation
//!   and night evaluation), optionally through the enhancer.
//! - [`builtin`]: the shipped trained model.
//! - [`train`]: the training run (`skyloc train features`), the export of
//!   the fused and multi-branch models, and the retrieval evaluation.
//!
//! Frames: images are row-major RGB, `[N, 3, H, W]` tensors; tile and drone
//! locations are in the dataset's loc frame (metres, see skyloc-dataset).
#![deny(missing_docs)]

pub mod builtin;
pub mod data;
pub mod error;
pub mod loss;
pub mod model;
pub mod night;
pub mod retrieve;
pub mod sampler;
pub mod train;

pub use error::{Error, Result};

//! skyloc-features: EffiVGG descriptors for drone-to-satellite retrieval.
//!
//! - [`model`]: the EffiVGG graph (training-time multi-branch RepVGG blocks
//!   with spatial attention) and its re-parameterisation into a deploy graph.
//! - [`sampler`]: the mutually exclusive batch sampler.
//! - [`retrieve`]: image preprocessing and top-K retrieval.
//! - [`embed`]: descriptors of an image stack with a model (inference).
//! - `loss` (feature `train`, candle): weighted InfoNCE and CLDP.
//! - [`data`]: a skyloc-dataset folder (drone frames, tiles, pair JSONs)
//!   in memory.
//! - `night` (feature `train`): low-light renders of drone frames (training augmentation
//!   and night evaluation), optionally through the enhancer.
//! - [`builtin`]: the shipped trained model.
//! - `train` (feature `train`): the training run (`skyloc train
//!   features`), the export of the fused and multi-branch models, and the
//!   retrieval evaluation.
//!
//! Without the `train` feature the crate is inference only (EffiVGG graphs,
//! preprocessing, embedding, retrieval, the shipped model): no candle, no
//! simulator, no enhancer.
//!
//! Frames: images are row-major RGB, `[N, 3, H, W]` tensors; tile and drone
//! locations are in the dataset's loc frame (metres, see skyloc-dataset).
#![deny(missing_docs)]

pub mod builtin;
pub mod data;
pub mod embed;
pub mod error;
#[cfg(feature = "train")]
pub mod loss;
pub mod model;
#[cfg(feature = "train")]
pub mod night;
pub mod retrieve;
pub mod sampler;
#[cfg(feature = "train")]
pub mod train;

pub use error::{Error, Result};

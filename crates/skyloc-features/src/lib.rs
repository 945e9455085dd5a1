//! skyloc-features: EffiVGG descriptors for drone-to-satellite retrieval.
//!
//! - [`model`]: the EffiVGG graph (training-time multi-branch RepVGG blocks
//!   with spatial attention) and its re-parameterisation into a deploy graph.
//! - [`sampler`]: the mutually exclusive batch sampler.
//! - [`retrieve`]: image preprocessing and top-K retrieval.
//! - `loss.rs` (candle, needs the candle-core dependency and `pub mod loss;`): weighted InfoNCE and CLDP.
#![deny(missing_docs)]

pub mod loss;
pub mod model;
pub mod retrieve;
pub mod sampler;

pub use skyloc_nn::{Error, Result};

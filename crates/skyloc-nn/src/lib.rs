//! skyloc-nn: the neural-network engine shared by skyloc-enhance,
//! skyloc-features and skyloc-pose.
//!
//! - [`graph`]: one description of a network (ops with exact semantics,
//!   named parameters, seeded initialisation).
//! - [`onnx`]: export of a [`Graph`] to an ONNX file that carries its I/O
//!   [`contract`] in the metadata.
//! - [`infer`]: inference behind one trait, with the tract backend (pure
//!   Rust, default) and ONNX Runtime (feature `onnxruntime`).
//! - `train` (feature `train`): CPU training with candle: the graph
//!   interpreter, AdamW, a cosine schedule, safetensors checkpoints,
//!   resumable seeded runs. Inference builds without candle.
//!
//! Frames: tensors are NCHW, row-major, f32; images are in [0, 1] unless a
//! model's contract says otherwise.
#![deny(missing_docs)]

pub mod contract;
pub mod error;
pub mod graph;
pub mod infer;
pub mod onnx;
pub mod reference;
pub mod rng;
pub mod tensor;
#[cfg(feature = "train")]
pub mod train;

pub use contract::{Dim, ModelContract, Normalisation, TensorSpec};
pub use error::{Error, Result};
pub use graph::{Graph, GraphBuilder, Node, Op, Value};
pub use infer::{BackendKind, Engine, InferOptions, Model};
pub use tensor::Tensor;

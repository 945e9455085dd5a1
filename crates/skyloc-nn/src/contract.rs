//! The I/O contract every skyloc model carries in its ONNX metadata.
//!
//! Stored as JSON under the metadata key [`CONTRACT_KEY`]. Readers check a
//! model against it before running (channels, fixed dims, multiples), so a
//! mismatched model fails with a clear error instead of garbage output.

use serde::{Deserialize, Serialize};

/// ONNX `metadata_props` key of the JSON contract.
pub const CONTRACT_KEY: &str = "skyloc.contract";

/// Current contract format version.
pub const CONTRACT_VERSION: u32 = 1;

/// One dimension of a tensor in the contract.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Dim {
    /// Exactly this size.
    Fixed(usize),
    /// Any size that is a multiple of `multiple_of` (1 = any), named like an
    /// ONNX `dim_param` ("N", "H", "W").
    Dynamic {
        /// The symbolic name.
        name: String,
        /// Sizes must be a multiple of this.
        multiple_of: usize,
    },
}

/// How raw values map to the tensor: `x = (raw * scale - mean[c]) / std[c]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalisation {
    /// Applied first (1/255 for 8-bit images).
    pub scale: f32,
    /// Per-channel mean subtracted after scaling.
    pub mean: Vec<f32>,
    /// Per-channel std divided after the mean.
    pub std: Vec<f32>,
}

impl Normalisation {
    /// Values in [0, 1] go in unchanged.
    pub fn unit(channels: usize) -> Self {
        Self {
            scale: 1.0,
            mean: vec![0.0; channels],
            std: vec![1.0; channels],
        }
    }
}

/// One input or output of a model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TensorSpec {
    /// Name in the ONNX graph.
    pub name: String,
    /// Dimensions (NCHW for images).
    pub shape: Vec<Dim>,
    /// For inputs: how to normalise raw data. None for outputs.
    pub normalisation: Option<Normalisation>,
    /// What the tensor means, in words.
    pub description: String,
}

/// The contract of one model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelContract {
    /// Format version ([`CONTRACT_VERSION`]).
    pub version: u32,
    /// The task: "enhance", "embed", "pose", or "test".
    pub task: String,
    /// The architecture name (e.g. "pyramid-attention-v1").
    pub architecture: String,
    /// Inputs, in graph order.
    pub inputs: Vec<TensorSpec>,
    /// Outputs, in graph order.
    pub outputs: Vec<TensorSpec>,
    /// Task-specific facts (descriptor size, training config digest, ...).
    pub extra: serde_json::Value,
}

impl ModelContract {
    /// How the (first) input is to be normalised, when the contract says:
    /// the one place callers read it from.
    pub fn input_normalisation(&self) -> Option<&Normalisation> {
        self.inputs.first().and_then(|i| i.normalisation.as_ref())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn input_normalisation_is_the_first_inputs() {
        let spec = |n: Option<Normalisation>| TensorSpec {
            name: "x".into(),
            shape: vec![Dim::Fixed(1)],
            normalisation: n,
            description: String::new(),
        };
        let norm = Normalisation::unit(3);
        let mut c = ModelContract {
            version: CONTRACT_VERSION,
            task: "test".into(),
            architecture: "none".into(),
            inputs: vec![spec(Some(norm.clone())), spec(None)],
            outputs: vec![],
            extra: serde_json::Value::Null,
        };
        assert_eq!(c.input_normalisation(), Some(&norm));
        c.inputs.swap(0, 1);
        assert_eq!(c.input_normalisation(), None);
        c.inputs.clear();
        assert_eq!(c.input_normalisation(), None);
    }
}

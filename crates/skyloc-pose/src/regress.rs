//! Running a deployed pose model (ONNX, backbone + head) on images.

use std::path::Path;

use skyloc_core::pose::Pose;
use skyloc_nn::infer::{InferOptions, Model};
use skyloc_nn::{Normalisation, Tensor};

use crate::data::{Rgb, preprocess};
use crate::model::pose_from_outputs;
use crate::model::{POSITION_NAME, PoseHeadParams, PoseNormalisation, QUATERNION_NAME, TASK};
use crate::{Error, Result};

/// Frames per inference call.
const BATCH: usize = 16;

/// A loaded pose model with what its contract says about its outputs.
#[derive(Debug)]
pub struct PoseRegressor {
    model: Model,
    head: PoseHeadParams,
    norm: PoseNormalisation,
    input_norm: Normalisation,
}

impl PoseRegressor {
    /// Loads an ONNX pose model from a file.
    pub fn load(path: &Path, opts: &InferOptions) -> Result<Self> {
        Self::from_model(Model::load(path, opts)?, path)
    }

    /// Loads an ONNX pose model from bytes (`name` in messages).
    pub fn from_bytes(bytes: &[u8], name: &str, opts: &InferOptions) -> Result<Self> {
        Self::from_model(Model::from_bytes(bytes, name, opts)?, Path::new(name))
    }

    fn from_model(model: Model, path: &Path) -> Result<Self> {
        let c = model.contract();
        let bad = |reason: String| Error::input(path, reason);
        if c.task != TASK {
            return Err(bad(format!(
                "a '{}' model, not a pose model ('{TASK}')",
                c.task
            )));
        }
        let names: Vec<&str> = c.outputs.iter().map(|o| o.name.as_str()).collect();
        if names != [POSITION_NAME, QUATERNION_NAME] {
            return Err(bad(format!("outputs {names:?}")));
        }
        let head: PoseHeadParams = serde_json::from_value(c.extra["head"].clone())
            .map_err(|e| bad(format!("contract extra.head: {e}")))?;
        let norm: PoseNormalisation = serde_json::from_value(c.extra["norm"].clone())
            .map_err(|e| bad(format!("contract extra.norm: {e}")))?;
        let input_norm = c
            .input_normalisation()
            .cloned()
            .ok_or_else(|| bad("the input has no normalisation".into()))?;
        Ok(Self {
            model,
            head,
            norm,
            input_norm,
        })
    }

    /// The head parameters (input size, attention).
    pub fn head(&self) -> &PoseHeadParams {
        &self.head
    }

    /// The position normalisation (the map frame statistics of training).
    pub fn normalisation(&self) -> &PoseNormalisation {
        &self.norm
    }

    /// Preprocesses one image for this model.
    pub fn input(&self, img: &Rgb) -> Result<Vec<f32>> {
        preprocess(img, self.head.width, self.head.height, &self.input_norm)
    }

    /// Poses of preprocessed inputs ([`input`](Self::input)), in order.
    pub fn run(&self, inputs: &[Vec<f32>]) -> Result<Vec<Pose>> {
        let (w, h) = (self.head.width, self.head.height);
        let mut out = Vec::with_capacity(inputs.len());
        for chunk in inputs.chunks(BATCH) {
            let mut data = Vec::with_capacity(chunk.len() * 3 * w * h);
            for x in chunk {
                data.extend_from_slice(x);
            }
            let t = Tensor::new(vec![chunk.len(), 3, h, w], data)?;
            let r = self.model.run(&[t])?;
            let (p, q) = match r.as_slice() {
                [p, q] => (p, q),
                _ => return Err(Error::param("model", "expected two outputs")),
            };
            for i in 0..chunk.len() {
                let pos = [p.data[i * 3], p.data[i * 3 + 1], p.data[i * 3 + 2]];
                let quat = [
                    q.data[i * 4],
                    q.data[i * 4 + 1],
                    q.data[i * 4 + 2],
                    q.data[i * 4 + 3],
                ];
                out.push(pose_from_outputs(pos, quat, &self.norm)?);
            }
        }
        Ok(out)
    }

    /// Poses of images.
    pub fn predict(&self, images: &[Rgb]) -> Result<Vec<Pose>> {
        let inputs: Vec<Vec<f32>> = images
            .iter()
            .map(|i| self.input(i))
            .collect::<Result<_>>()?;
        self.run(&inputs)
    }
}

//! The pose network: a head on the stage outputs of the shipped (fused)
//! EffiVGG backbone, as a [`skyloc_nn::Graph`], and the deployed model
//! (backbone + head in one graph, one ONNX file).
//!
//! # Architecture (spec-models section 3)
//!
//! Inputs of the head: the outputs of EffiVGG stages 2, 3 and 4 (strides 4,
//! 8, 16; [`skyloc_features::model::stage_output_names`]).
//!
//! 1. **Multi-level fusion.** Stage 2 is average-pooled 4x4, stage 3 2x2,
//!    to the stage-4 grid; the three are concatenated and mixed by a 1x1
//!    conv + BN + ReLU to `fusion_width` channels: `F`.
//! 2. **Channel attention** (squeeze and excitation):
//!    `w = sigmoid(W2 relu(W1 GAP(F)))`, `F' = w * F`. `W1`, `W2` are 1x1
//!    convolutions with bias on the `[N, C, 1, 1]` pooled vector, i.e. fully
//!    connected layers (`C -> C / se_reduction -> C`). With
//!    `attention = false` the gate is left out (`F' = F`): the ablation.
//! 3. **Two heads**, translation and rotation, each: 3x3 conv + BN + ReLU
//!    with a skip connection (`H = relu(F' + BN(conv(F')))`), flatten (the
//!    grid keeps the layout, which absolute regression needs), a fully
//!    connected layer + ReLU to `hidden`, and a fully connected output: 3
//!    values (the normalised camera centre) or 4 (a quaternion, then L2
//!    normalised to unit length).
//!
//! # What is regressed (frames)
//!
//! - `position`: the camera **centre** `C` in the map frame (x east, y
//!   north, z up, metres), normalised per axis: `(C - mean) / std` with the
//!   training set's statistics, stored in the contract's `extra` (see
//!   [`PoseNormalisation`]). The centre, not the world-to-camera `t = -R C`,
//!   so that position and rotation errors do not mix.
//! - `quaternion`: the **world-to-camera** rotation, scalar first
//!   `(w, x, y, z)`, unit length. The graph cannot branch, so the sign
//!   canonicalisation (`w >= 0`) happens when the output is read
//!   ([`canonical_quaternion`]); the loss is sign-invariant.
//!
//! The input is a fixed `width x height` RGB image (the flatten fixes the
//! grid), ImageNet-normalised like the backbone's.

use serde::{Deserialize, Serialize};
use skyloc_core::pose::{Pose, Quat};
use skyloc_features::model::{
    EffiVggParams, IMAGENET_MEAN, IMAGENET_STD, INPUT_NAME, OUTPUT_NAME as DESCRIPTOR_NAME,
    STAGE_STRIDE, STAGES, stage_output_names,
};
use skyloc_nn::contract::CONTRACT_VERSION;
use skyloc_nn::{Dim, Graph, GraphBuilder, ModelContract, Normalisation, TensorSpec, Value};

use crate::{Error, Result};

/// Output name of the normalised camera centre `[N, 3]`.
pub const POSITION_NAME: &str = "position";
/// Output name of the unit quaternion `[N, 4]`.
pub const QUATERNION_NAME: &str = "quaternion";
/// Architecture name written into the contract.
pub const ARCHITECTURE: &str = "skyloc-pose-v1";
/// Contract task.
pub const TASK: &str = "pose";
/// The backbone stages the head reads (0-based): 2, 3 and 4 of the paper.
pub const FUSED_STAGES: [usize; 3] = [1, 2, 3];
/// Position outputs.
const POSITION_DIMS: usize = 3;
/// Quaternion outputs.
const QUATERNION_DIMS: usize = 4;
/// Kernel of the head convolutions.
const HEAD_KERNEL: usize = 3;
/// RGB channels.
const RGB: usize = 3;

/// Head hyper-parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PoseHeadParams {
    /// Input width, pixels (a multiple of the backbone's 32).
    pub width: usize,
    /// Input height, pixels.
    pub height: usize,
    /// Channels after the multi-level fusion.
    pub fusion_width: usize,
    /// Squeeze-and-excitation reduction ratio.
    pub se_reduction: usize,
    /// Hidden units of each head's fully connected layer.
    pub hidden: usize,
    /// Channel attention on (off: the ablation).
    pub attention: bool,
    /// Feed the backbone's global descriptor to both heads' fully
    /// connected layers (a skip connection from the retrieval head).
    pub descriptor_skip: bool,
    /// Average the heads' feature maps over the grid before the fully
    /// connected layers (fewer parameters, no spatial layout) instead of
    /// flattening the grid.
    pub global_pool: bool,
}

impl Default for PoseHeadParams {
    fn default() -> Self {
        Self {
            width: 128,
            height: 96,
            fusion_width: 64,
            se_reduction: 4,
            hidden: 512,
            attention: true,
            descriptor_skip: true,
            global_pool: false,
        }
    }
}

/// Per-axis normalisation of the regressed camera centre (map frame,
/// metres): `position = (C - mean) / std`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseNormalisation {
    /// Mean camera centre of the training set.
    pub mean: [f64; 3],
    /// Per-axis standard deviation of the training centres (> 0).
    pub std: [f64; 3],
}

impl PoseNormalisation {
    /// Statistics of `centres` (population std, floored at `min_std`).
    pub fn from_centres(centres: &[[f64; 3]], min_std: f64) -> Result<Self> {
        if centres.is_empty() {
            return Err(Error::param("centres", "no training poses"));
        }
        let n = centres.len() as f64;
        let mut mean = [0.0; 3];
        for c in centres {
            for a in 0..3 {
                mean[a] += c[a] / n;
            }
        }
        let mut std = [0.0; 3];
        for c in centres {
            for a in 0..3 {
                std[a] += (c[a] - mean[a]).powi(2) / n;
            }
        }
        Ok(Self {
            mean,
            std: std.map(|v| v.sqrt().max(min_std)),
        })
    }

    /// `(C - mean) / std`.
    pub fn normalise(&self, c: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|a| (c[a] - self.mean[a]) / self.std[a])
    }

    /// `mean + p * std`.
    pub fn denormalise(&self, p: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|a| self.mean[a] + p[a] * self.std[a])
    }
}

impl PoseHeadParams {
    /// Checks every field's domain against the backbone.
    pub fn validate(&self, backbone: &EffiVggParams) -> Result<()> {
        let m = backbone.input_multiple;
        if self.width == 0
            || self.height == 0
            || !self.width.is_multiple_of(m)
            || !self.height.is_multiple_of(m)
        {
            return Err(Error::param(
                "input size",
                format!(
                    "{}x{} must be positive multiples of {m}",
                    self.width, self.height
                ),
            ));
        }
        if self.fusion_width == 0 || self.hidden == 0 {
            return Err(Error::param("head", "fusion_width and hidden must be > 0"));
        }
        if self.se_reduction == 0 || self.fusion_width / self.se_reduction == 0 {
            return Err(Error::param(
                "se_reduction",
                format!("{} must be in 1..={}", self.se_reduction, self.fusion_width),
            ));
        }
        Ok(())
    }

    /// The grid of the last stage: `(width, height) / 2^STAGES` (stride 16).
    pub fn grid(&self) -> (usize, usize) {
        let down = STAGE_STRIDE.pow(STAGES as u32);
        (self.width / down, self.height / down)
    }

    /// The contract of the deployed model (backbone + head).
    pub fn contract(&self, backbone: &EffiVggParams, norm: &PoseNormalisation) -> ModelContract {
        let batch = Dim::Dynamic {
            name: "N".into(),
            multiple_of: 1,
        };
        ModelContract {
            version: CONTRACT_VERSION,
            task: TASK.into(),
            architecture: ARCHITECTURE.into(),
            inputs: vec![TensorSpec {
                name: INPUT_NAME.into(),
                shape: vec![
                    batch.clone(),
                    Dim::Fixed(RGB),
                    Dim::Fixed(self.height),
                    Dim::Fixed(self.width),
                ],
                normalisation: Some(Normalisation {
                    scale: 1.0,
                    mean: IMAGENET_MEAN.to_vec(),
                    std: IMAGENET_STD.to_vec(),
                }),
                description: "RGB drone image, values in [0, 1] before normalisation".into(),
            }],
            outputs: vec![
                TensorSpec {
                    name: POSITION_NAME.into(),
                    shape: vec![batch.clone(), Dim::Fixed(POSITION_DIMS)],
                    normalisation: None,
                    description: "camera centre in the map frame, (C - mean) / std (extra.norm)"
                        .into(),
                },
                TensorSpec {
                    name: QUATERNION_NAME.into(),
                    shape: vec![batch, Dim::Fixed(QUATERNION_DIMS)],
                    normalisation: None,
                    description: "world-to-camera rotation (w, x, y, z), unit length".into(),
                },
            ],
            extra: serde_json::json!({
                "head": self,
                "backbone": backbone,
                "norm": norm,
            }),
        }
    }
}

/// One head: conv + BN + skip + ReLU, flatten, FC + ReLU, FC.
fn head(
    b: &mut GraphBuilder,
    prefix: &str,
    x: &Value,
    params: &PoseHeadParams,
    outputs: usize,
    out_name: &str,
    descriptor: Option<&Value>,
) -> Value {
    let c = b.conv(
        &format!("{prefix}.conv"),
        x,
        x.channels,
        HEAD_KERNEL,
        1,
        1,
        false,
    );
    let n = b.batch_norm(&format!("{prefix}.bn"), &c);
    let s = b.add(&format!("{prefix}.skip"), x, &n);
    let r = b.relu(&format!("{prefix}.relu"), &s);
    let f = if params.global_pool {
        let g = b.global_avg_pool(&format!("{prefix}.pool"), &r);
        b.flatten(&format!("{prefix}.flatten"), &g, x.channels)
    } else {
        let (gw, gh) = params.grid();
        b.flatten(&format!("{prefix}.flatten"), &r, x.channels * gw * gh)
    };
    let f = match descriptor {
        Some(d) => b.concat(&format!("{prefix}.with_descriptor"), &[&f, d]),
        None => f,
    };
    let h = b.gemm(&format!("{prefix}.fc1"), &f, params.hidden);
    let h = b.relu(&format!("{prefix}.fc1_relu"), &h);
    b.gemm(out_name, &h, outputs)
}

/// The head graph with seeded initial parameters: inputs are the backbone's
/// stage outputs ([`FUSED_STAGES`]) under their backbone names, outputs
/// [`POSITION_NAME`] and [`QUATERNION_NAME`]. The contract is the deployed
/// model's.
pub fn build_head(
    params: &PoseHeadParams,
    backbone: &EffiVggParams,
    norm: &PoseNormalisation,
    seed: u64,
) -> Result<Graph> {
    params.validate(backbone)?;
    let names = stage_output_names(backbone);
    let mut b = GraphBuilder::new("pose-head", seed, params.contract(backbone, norm));
    let last = STAGES - 1;
    let mut levels = Vec::new();
    for &s in &FUSED_STAGES {
        let x = b.input(&names[s], backbone.widths[s]);
        let pool = STAGE_STRIDE.pow((last - s) as u32);
        levels.push(if pool > 1 {
            b.avg_pool(&format!("pose.pool{s}"), &x, pool, pool)
        } else {
            x
        });
    }
    // The backbone's global descriptor (place identity) as a skip input
    // of both heads' fully connected layers.
    let descriptor = params
        .descriptor_skip
        .then(|| b.input(DESCRIPTOR_NAME, backbone.descriptor_dim));
    let refs: Vec<&Value> = levels.iter().collect();
    let cat = b.concat("pose.concat", &refs);
    let mix = b.conv("pose.fuse", &cat, params.fusion_width, 1, 1, 1, false);
    let mix = b.batch_norm("pose.fuse_bn", &mix);
    let f = b.relu("pose.fuse_relu", &mix);
    let f = if params.attention {
        let squeeze = b.global_avg_pool("pose.se_pool", &f);
        let w1 = b.conv(
            "pose.se_fc1",
            &squeeze,
            params.fusion_width / params.se_reduction,
            1,
            1,
            1,
            true,
        );
        let w1 = b.relu("pose.se_relu", &w1);
        let w2 = b.conv("pose.se_fc2", &w1, params.fusion_width, 1, 1, 1, true);
        let gate = b.sigmoid("pose.se_gate", &w2);
        b.mul("pose.se_mul", &f, &gate)
    } else {
        f
    };
    let pos_out = head(
        &mut b,
        "pose.t",
        &f,
        params,
        POSITION_DIMS,
        POSITION_NAME,
        descriptor.as_ref(),
    );
    let q = head(
        &mut b,
        "pose.q",
        &f,
        params,
        QUATERNION_DIMS,
        "pose.q.fc2",
        descriptor.as_ref(),
    );
    let q_out = b.l2_normalize(QUATERNION_NAME, &q);
    b.output(&pos_out);
    b.output(&q_out);
    Ok(b.finish()?)
}

/// The deployed pose model: `backbone` (a deploy EffiVGG graph) pruned to
/// the values `head` reads, followed by `head`.
pub fn compose(backbone: &Graph, head: &Graph) -> Result<Graph> {
    let trunk = backbone_taps_for(backbone, head)?;
    Ok(trunk.chain(head, "skyloc-pose", head.contract.clone())?)
}

/// The backbone pruned to the values `head` reads (the stage outputs in
/// [`FUSED_STAGES`] order, then the descriptor when the head uses it), in
/// the head's input order: for precomputing features during training.
pub fn backbone_taps_for(backbone: &Graph, head: &Graph) -> Result<Graph> {
    let taps: Vec<&str> = head.inputs.iter().map(|(n, _)| n.as_str()).collect();
    Ok(backbone.pruned(&taps)?)
}

/// `q` or `-q`, whichever has `w >= 0` (ties: the first non-zero component
/// positive), normalised.
pub fn canonical_quaternion(q: [f64; 4]) -> Result<Quat> {
    let first = q.iter().copied().find(|v| *v != 0.0).unwrap_or(1.0);
    let s = if q[0] < 0.0 || (q[0] == 0.0 && first < 0.0) {
        -1.0
    } else {
        1.0
    };
    Ok(Quat::new(s * q[0], s * q[1], s * q[2], s * q[3])?)
}

/// The pose from one row of the model's outputs.
pub fn pose_from_outputs(
    position: [f32; 3],
    quaternion: [f32; 4],
    norm: &PoseNormalisation,
) -> Result<Pose> {
    let c = norm.denormalise(position.map(f64::from));
    let q = canonical_quaternion(quaternion.map(f64::from))?;
    Ok(Pose::from_rotation_and_center(q, c))
}

#[cfg(test)]
mod tests {
    use super::*;
    use skyloc_nn::Tensor;
    use skyloc_nn::rng::SplitMix64;

    fn small_backbone() -> EffiVggParams {
        EffiVggParams {
            widths: [4, 8, 8, 16],
            blocks: [1, 1, 1, 1],
            descriptor_dim: 8,
            ..EffiVggParams::default()
        }
    }

    fn norm() -> PoseNormalisation {
        PoseNormalisation {
            mean: [10.0, -5.0, 200.0],
            std: [100.0, 50.0, 20.0],
        }
    }

    #[test]
    fn composed_model_outputs_unit_quaternions_and_matches_the_two_stage_run() {
        let bp = small_backbone();
        let hp = PoseHeadParams {
            width: 64,
            height: 32,
            fusion_width: 8,
            se_reduction: 2,
            hidden: 6,
            attention: true,
            descriptor_skip: true,
            global_pool: false,
        };
        let backbone = skyloc_features::model::build_deploy_skeleton(&bp).unwrap();
        let head = build_head(&hp, &bp, &norm(), 3).unwrap();
        let full = compose(&backbone, &head).unwrap();
        assert_eq!(full.outputs, vec![POSITION_NAME, QUATERNION_NAME]);
        // The descriptor feeds the heads.
        assert!(
            full.nodes
                .iter()
                .any(|n| n.name == "pose.t.with_descriptor")
        );
        let mut rng = SplitMix64::new(1);
        let x = Tensor::new(
            vec![2, 3, 32, 64],
            (0..2 * 3 * 32 * 64).map(|_| rng.normal() as f32).collect(),
        )
        .unwrap();
        let out = skyloc_nn::reference::run(&full, std::slice::from_ref(&x)).unwrap();
        assert_eq!(out[0].shape, vec![2, 3]);
        assert_eq!(out[1].shape, vec![2, 4]);
        for q in out[1].data.chunks(4) {
            let n: f32 = q.iter().map(|v| v * v).sum();
            assert!((n - 1.0).abs() < 1e-5, "{n}");
        }
        let taps = backbone_taps_for(&backbone, &head).unwrap();
        let f = skyloc_nn::reference::run(&taps, &[x]).unwrap();
        let two = skyloc_nn::reference::run(&head, &f).unwrap();
        assert!(two[0].max_abs_diff(&out[0]).unwrap() < 1e-5);
        assert!(two[1].max_abs_diff(&out[1]).unwrap() < 1e-5);
        // The deployed model also runs through ONNX (tract).
        let bytes = skyloc_nn::onnx::to_onnx_bytes(&full).unwrap();
        let m = skyloc_nn::Model::from_bytes(&bytes, "pose", &Default::default()).unwrap();
        let xo = Tensor::new(
            vec![1, 3, 32, 64],
            (0..3 * 32 * 64).map(|i| (i % 7) as f32 * 0.1).collect(),
        )
        .unwrap();
        let a = m.run(std::slice::from_ref(&xo)).unwrap();
        let r = skyloc_nn::reference::run(&full, &[xo]).unwrap();
        assert!(a[0].max_abs_diff(&r[0]).unwrap() < 1e-4);
        assert!(a[1].max_abs_diff(&r[1]).unwrap() < 1e-4);
    }

    #[test]
    fn ablation_without_attention_has_no_gate_and_bad_sizes_are_refused() {
        let bp = small_backbone();
        let hp = PoseHeadParams {
            width: 64,
            height: 32,
            attention: false,
            ..PoseHeadParams::default()
        };
        let g = build_head(&hp, &bp, &norm(), 0).unwrap();
        assert!(g.nodes.iter().all(|n| !n.name.starts_with("pose.se_")));
        // The pooled head drops the grid layout: fewer parameters.
        let pooled = PoseHeadParams {
            global_pool: true,
            ..hp.clone()
        };
        let gp = build_head(&pooled, &bp, &norm(), 0).unwrap();
        assert!(gp.param_count() < g.param_count());
        let bad = PoseHeadParams { width: 60, ..hp };
        assert!(build_head(&bad, &bp, &norm(), 0).is_err());
    }

    #[test]
    fn canonical_sign_and_normalisation_round_trip() {
        let q = canonical_quaternion([-0.5, 0.5, -0.5, 0.5]).unwrap();
        assert!(q.w() > 0.0);
        assert!((q.x() + 0.5).abs() < 1e-12);
        let n = norm();
        let c = [123.0, -45.0, 210.0];
        let back = n.denormalise(n.normalise(c));
        for a in 0..3 {
            assert!((back[a] - c[a]).abs() < 1e-9);
        }
        let p = pose_from_outputs([0.1, 0.2, -0.3], [0.0, -1.0, 0.0, 0.0], &n).unwrap();
        let cc = p.camera_center();
        assert!((cc[0] - 20.0).abs() < 1e-6 && (cc[2] - 194.0).abs() < 1e-4);
        let s = PoseNormalisation::from_centres(&[[0.0, 0.0, 1.0], [2.0, 0.0, 1.0]], 1.0).unwrap();
        assert_eq!(s.mean, [1.0, 0.0, 1.0]);
        assert_eq!(s.std, [1.0, 1.0, 1.0]);
    }
}

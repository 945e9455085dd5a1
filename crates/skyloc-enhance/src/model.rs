//! The pyramid attention network (spec-models.md section 1) as a
//! [`skyloc_nn::Graph`].
//!
//! Three levels: the input `I_0` and `I_1 = AvgPool2(I_0)`,
//! `I_2 = AvgPool2(I_1)`. At each level `F_l = relu(conv3x3(I_l -> C_l))`,
//! the attention map `A_l = sigmoid(conv3x3(relu(conv3x3(F_l -> C_l)) -> 1))`
//! and `R_l = A_l * F_l` (broadcast over channels). Level 2 also has an
//! image-level gate `g = sigmoid(conv1x1(GlobalAvgPool(F_2)))` (`[N,C_2,1,1]`,
//! the brightness cue), `R_2 = g * A_2 * F_2`. Aggregation, coarse to fine:
//! `U_1 = up(conv1x1(R_2 -> C_1)) + R_1`, `G_1 = relu(conv3x3(U_1))`,
//! `U_0 = up(conv1x1(G_1 -> C_0)) + R_0`, `G_0 = relu(conv3x3(U_0))`,
//! `delta = conv3x3(G_0 -> 3)`, output `clip(I_0 + delta, 0, 1)`.
//!
//! The 1x1 convolutions run *before* the bilinear 2x upsampling: both are
//! linear and the upsampling weights sum to one, so `up(conv1x1(x)) =
//! conv1x1(up(x))` exactly, at a quarter of the cost.

use serde::{Deserialize, Serialize};
use skyloc_nn::contract::{CONTRACT_VERSION, Dim, ModelContract, Normalisation, TensorSpec};
use skyloc_nn::{Graph, GraphBuilder};

use crate::{Error, Result};

/// Task name in the model contract.
pub const TASK: &str = "enhance";
/// Architecture name in the model contract.
pub const ARCHITECTURE: &str = "pyramid-attention-v1";
/// Input name.
pub const INPUT: &str = "image";
/// Output name.
pub const OUTPUT: &str = "enhanced";
/// Input height and width must be a multiple of this (two 2x poolings).
pub const MULTIPLE_OF: usize = 4;
/// Image channels (RGB).
pub const RGB: usize = 3;
/// Scale applied to the initial weights of the final `delta` convolution so
/// the untrained network starts close to the identity.
pub const DELTA_INIT_SCALE: f32 = 0.1;
/// Pyramid levels.
pub const LEVELS: usize = 3;

/// Network size.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EnhanceNetParams {
    /// Feature channels per level, full resolution first.
    pub channels: [usize; LEVELS],
    /// Seed of the initial parameters.
    pub seed: u64,
}

impl Default for EnhanceNetParams {
    fn default() -> Self {
        Self {
            // The shipped model: the smallest widths that beat the classical
            // baselines and reach 10 frames/s (tract) at 512 x 384;
            // [8, 16, 32] is better and 3x slower (docs/ENHANCE.md).
            channels: [4, 8, 16],
            seed: 0,
        }
    }
}

/// The I/O contract of the enhancer.
pub fn contract(params: &EnhanceNetParams) -> ModelContract {
    let dims = || {
        vec![
            Dim::Dynamic {
                name: "N".into(),
                multiple_of: 1,
            },
            Dim::Fixed(RGB),
            Dim::Dynamic {
                name: "H".into(),
                multiple_of: MULTIPLE_OF,
            },
            Dim::Dynamic {
                name: "W".into(),
                multiple_of: MULTIPLE_OF,
            },
        ]
    };
    ModelContract {
        version: CONTRACT_VERSION,
        task: TASK.into(),
        architecture: ARCHITECTURE.into(),
        inputs: vec![TensorSpec {
            name: INPUT.into(),
            shape: dims(),
            normalisation: Some(Normalisation::unit(RGB)),
            description: "low-light RGB image in [0, 1], NCHW".into(),
        }],
        outputs: vec![TensorSpec {
            name: OUTPUT.into(),
            shape: dims(),
            normalisation: None,
            description: "enhanced RGB image in [0, 1], NCHW".into(),
        }],
        extra: serde_json::json!({ "channels": params.channels }),
    }
}

/// Builds the network with seeded initial parameters.
pub fn build(params: &EnhanceNetParams) -> Result<Graph> {
    if params.channels.contains(&0) {
        return Err(Error::param(
            "enhance_net.channels",
            format!("{:?} must all be positive", params.channels),
        ));
    }
    let [c0, c1, c2] = params.channels;
    let mut b = GraphBuilder::new("enhance", params.seed, contract(params));
    let i0 = b.input(INPUT, RGB);
    let i1 = b.avg_pool("l1.pool", &i0, 2, 2);
    let i2 = b.avg_pool("l2.pool", &i1, 2, 2);
    let mut refined = Vec::with_capacity(LEVELS);
    for (l, (inp, c)) in [(&i0, c0), (&i1, c1), (&i2, c2)].into_iter().enumerate() {
        let f = b.conv(&format!("l{l}.feat"), inp, c, 3, 1, 1, true);
        let f = b.relu(&format!("l{l}.feat.relu"), &f);
        let a = b.conv(&format!("l{l}.att1"), &f, c, 3, 1, 1, true);
        let a = b.relu(&format!("l{l}.att1.relu"), &a);
        let a = b.conv(&format!("l{l}.att2"), &a, 1, 3, 1, 1, true);
        let a = b.sigmoid(&format!("l{l}.att"), &a);
        let r = b.mul(&format!("l{l}.refined"), &f, &a);
        refined.push((f, r));
    }
    let (f2, r2) = &refined[2];
    let g = b.global_avg_pool("l2.gap", f2);
    let g = b.conv("l2.gate", &g, c2, 1, 1, 1, true);
    let g = b.sigmoid("l2.gate.sigmoid", &g);
    let r2 = b.mul("l2.gated", r2, &g);
    let p1 = b.conv("agg1.proj", &r2, c1, 1, 1, 1, true);
    let u1 = b.upsample2x("agg1.up", &p1);
    let u1 = b.add("agg1.sum", &u1, &refined[1].1);
    let g1 = b.conv("agg1.conv", &u1, c1, 3, 1, 1, true);
    let g1 = b.relu("agg1.relu", &g1);
    let p0 = b.conv("agg0.proj", &g1, c0, 1, 1, 1, true);
    let u0 = b.upsample2x("agg0.up", &p0);
    let u0 = b.add("agg0.sum", &u0, &refined[0].1);
    let g0 = b.conv("agg0.conv", &u0, c0, 3, 1, 1, true);
    let g0 = b.relu("agg0.relu", &g0);
    let delta = b.conv("delta", &g0, RGB, 3, 1, 1, true);
    if let Some(w) = b.param_mut("delta.weight") {
        w.data.iter_mut().for_each(|v| *v *= DELTA_INIT_SCALE);
    }
    let out = b.add("residual", &i0, &delta);
    let out = b.clip(OUTPUT, &out, 0.0, 1.0);
    b.output(&out);
    Ok(b.finish()?)
}

/// Multiply-adds per full-resolution pixel (convolutions only), for the
/// budget in the docs.
pub fn macs_per_pixel(params: &EnhanceNetParams) -> f64 {
    let [c0, c1, c2] = params.channels.map(|c| c as f64);
    let k = 9.0;
    let level = |cin: f64, c: f64| cin * c * k + c * c * k + c * k;
    let r = RGB as f64;
    level(r, c0)
        + level(r, c1) / 4.0
        + level(r, c2) / 16.0
        + c2 * c1 / 16.0
        + c1 * c1 * k / 4.0
        + c1 * c0 / 4.0
        + c0 * c0 * k
        + c0 * r * k
}

/// Checks that a model contract is an enhancer's (task, one RGB input and output).
pub fn check_contract(c: &ModelContract, model: &str) -> Result<()> {
    let bad = |reason: String| Error::Model {
        model: model.to_owned(),
        reason,
    };
    if c.task != TASK {
        return Err(bad(format!(
            "task is {:?}, not an enhancement model ({TASK:?})",
            c.task
        )));
    }
    if c.inputs.len() != 1 || c.outputs.len() != 1 {
        return Err(bad(format!(
            "{} inputs and {} outputs; an enhancer has one of each",
            c.inputs.len(),
            c.outputs.len()
        )));
    }
    for spec in c.inputs.iter().chain(&c.outputs) {
        if spec.shape.len() != 4 || spec.shape[1] != Dim::Fixed(RGB) {
            return Err(bad(format!(
                "{} has shape {:?}; [N, 3, H, W] expected",
                spec.name, spec.shape
            )));
        }
    }
    Ok(())
}

/// The multiple the model needs H and W to be (from its contract).
pub fn required_multiple(c: &ModelContract) -> usize {
    c.inputs
        .first()
        .map(|s| {
            s.shape
                .iter()
                .skip(2)
                .map(|d| match d {
                    Dim::Dynamic { multiple_of, .. } => (*multiple_of).max(1),
                    Dim::Fixed(_) => 1,
                })
                .fold(1, usize::max)
        })
        .unwrap_or(1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use skyloc_nn::Tensor;

    #[test]
    fn builds_within_budget_and_runs() {
        let p = EnhanceNetParams::default();
        let g = build(&p).unwrap();
        let n = g.param_count();
        assert!(n > 5_000 && n < 1_000_000, "{n} parameters");
        let macs = macs_per_pixel(&p);
        assert!(macs < 4_500.0 && macs > 500.0, "{macs} MACs/pixel");
        check_contract(&g.contract, "t").unwrap();
        assert_eq!(required_multiple(&g.contract), MULTIPLE_OF);
        // Reference interpreter: the output has the input shape, in [0, 1],
        // and stays near the input (small initial delta).
        let (h, w) = (8, 12);
        let data: Vec<f32> = (0..RGB * h * w).map(|i| (i % 17) as f32 / 17.0).collect();
        let x = Tensor::new(vec![1, RGB, h, w], data).unwrap();
        let y = skyloc_nn::reference::run(&g, std::slice::from_ref(&x)).unwrap();
        assert_eq!(y[0].shape, x.shape);
        assert!(y[0].data.iter().all(|v| (0.0..=1.0).contains(v)));
        assert!(y[0].max_abs_diff(&x).unwrap() < 1.0);
    }

    #[test]
    fn contract_check_rejects_other_models() {
        let mut c = contract(&EnhanceNetParams::default());
        c.task = "embed".into();
        assert!(
            check_contract(&c, "m")
                .unwrap_err()
                .to_string()
                .contains("embed")
        );
        let mut c = contract(&EnhanceNetParams::default());
        c.inputs[0].shape[1] = Dim::Fixed(1);
        assert!(check_contract(&c, "m").is_err());
        assert!(
            build(&EnhanceNetParams {
                channels: [0, 1, 1],
                seed: 0
            })
            .is_err()
        );
    }
}

//! EffiVGG: a RepVGG-style backbone with spatial attention, as a
//! [`skyloc_nn::Graph`], and its re-parameterisation into a deploy graph.
//!
//! # Architecture
//!
//! Four stages; stage `s` has `blocks[s]` blocks of width `widths[s]`. The
//! first block of every stage has stride 2 (the downsampling), the others
//! stride 1. A training-time block computes, from its input `x`,
//!
//! `S = BN(conv3x3(x)) + BN(conv1x1(x)) [+ BN(x)]`
//!
//! where the identity branch exists only when input and output widths are
//! equal and the stride is 1. In attention stages (default: the 2nd and 3rd)
//! the block output is
//!
//! `y = relu(S + A * S)`, with `A = sigmoid(g(S))`,
//!
//! where `g` is a 1x1 convolution with bias from the `C` channels of `S` to
//! one channel (a spatial map `[N,1,H,W]`, broadcast over channels). Other
//! stages output `relu(S)`. Because `A` is computed from `S` (not from the
//! individual branches), it survives fusion unchanged: the deploy block is
//! `S = conv3x3_fused(x) + bias`, followed by exactly the same attention
//! operator (`g`, sigmoid, product, sum, ReLU), with the same parameters.
//!
//! Head: GeM (`p = gem_p`) -> Flatten -> Gemm(`descriptor_dim`) -> L2
//! normalisation. Input `"image"` `[N,3,H,W]`, `H` and `W` multiples of
//! `input_multiple`, values in [0, 1] normalised with the ImageNet mean and
//! std (recorded in the contract). Output `"descriptor"` `[N, D]`.
//!
//! # Fusion (spec section 2)
//!
//! Every BN is folded into its branch kernel: `t = gamma / sqrt(var + eps)`,
//! `K' = K t`, `b' = beta - mean t`. The 1x1 kernel is zero-padded to 3x3
//! (centre tap). The identity is a 3x3 kernel with 1 at the centre of
//! output channel `i`, input channel `i mod (C / groups)`, then BN-folded
//! the same way. Kernels and biases are summed (in f64, then rounded to f32).

use serde::{Deserialize, Serialize};
use skyloc_nn::contract::CONTRACT_VERSION;
use skyloc_nn::{
    Dim, Graph, GraphBuilder, ModelContract, Normalisation, Op, Tensor, TensorSpec, Value,
};

use crate::{Error, Result};

/// Number of backbone stages.
pub const STAGES: usize = 4;
/// Every stage downsamples by this factor (stride of its first block).
pub const STAGE_STRIDE: usize = 2;
/// Graph input name.
pub const INPUT_NAME: &str = "image";
/// Graph output name.
pub const OUTPUT_NAME: &str = "descriptor";
/// Image channels.
pub const IMAGE_CHANNELS: usize = 3;
/// ImageNet channel means (RGB, for values in [0, 1]).
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet channel standard deviations (RGB).
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];
/// Architecture name written into the contract.
pub const ARCHITECTURE: &str = "effivgg-v1";
/// Contract task.
pub const TASK: &str = "embed";
/// Kernel size of the main (fused) branch.
const K3: usize = 3;
/// Centre tap of a 3x3 kernel.
const CENTRE: usize = 1;

/// Architecture hyper-parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EffiVggParams {
    /// Channel width of each stage.
    pub widths: [usize; STAGES],
    /// Number of blocks in each stage (at least 1).
    pub blocks: [usize; STAGES],
    /// Which stages carry the spatial attention operator.
    pub attention_stages: [bool; STAGES],
    /// Descriptor size `D`.
    pub descriptor_dim: usize,
    /// GeM power.
    pub gem_p: f32,
    /// Input height and width must be multiples of this (a multiple of
    /// `2^STAGES`).
    pub input_multiple: usize,
}

impl Default for EffiVggParams {
    fn default() -> Self {
        Self {
            widths: [16, 32, 64, 128],
            blocks: [1, 2, 2, 1],
            attention_stages: [false, true, true, false],
            descriptor_dim: 256,
            gem_p: 3.0,
            input_multiple: 32,
        }
    }
}

impl EffiVggParams {
    /// Checks every field's domain.
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &'static str, reason: String| Err(Error::Param { name, reason });
        if self.widths.contains(&0) {
            return bad(
                "widths",
                format!("{:?}: every width must be > 0", self.widths),
            );
        }
        if self.blocks.contains(&0) {
            return bad(
                "blocks",
                format!("{:?}: every stage needs a block", self.blocks),
            );
        }
        if self.descriptor_dim == 0 {
            return bad("descriptor_dim", "must be > 0".into());
        }
        if !(self.gem_p.is_finite() && self.gem_p > 0.0) {
            return bad("gem_p", format!("{} must be finite and > 0", self.gem_p));
        }
        let down = STAGE_STRIDE.pow(STAGES as u32);
        if self.input_multiple == 0 || !self.input_multiple.is_multiple_of(down) {
            return bad(
                "input_multiple",
                format!(
                    "{} must be a positive multiple of {down}",
                    self.input_multiple
                ),
            );
        }
        Ok(())
    }

    /// The I/O contract (identical for the training and the deploy graph).
    pub fn contract(&self) -> ModelContract {
        let dynamic = |name: &str, multiple_of: usize| Dim::Dynamic {
            name: name.into(),
            multiple_of,
        };
        ModelContract {
            version: CONTRACT_VERSION,
            task: TASK.into(),
            architecture: ARCHITECTURE.into(),
            inputs: vec![TensorSpec {
                name: INPUT_NAME.into(),
                shape: vec![
                    dynamic("N", 1),
                    Dim::Fixed(IMAGE_CHANNELS),
                    dynamic("H", self.input_multiple),
                    dynamic("W", self.input_multiple),
                ],
                normalisation: Some(Normalisation {
                    scale: 1.0,
                    mean: IMAGENET_MEAN.to_vec(),
                    std: IMAGENET_STD.to_vec(),
                }),
                description: "RGB image, values in [0, 1] before normalisation".into(),
            }],
            outputs: vec![TensorSpec {
                name: OUTPUT_NAME.into(),
                shape: vec![dynamic("N", 1), Dim::Fixed(self.descriptor_dim)],
                normalisation: None,
                description: "L2-normalised global descriptor".into(),
            }],
            extra: serde_json::json!({
                "descriptor_dim": self.descriptor_dim,
                "effivgg": self,
            }),
        }
    }

    /// The blocks in order: (name prefix, in channels, out channels, stride, attention).
    fn block_plan(&self) -> Vec<BlockSpec> {
        let mut plan = Vec::new();
        let mut cin = IMAGE_CHANNELS;
        for s in 0..STAGES {
            for b in 0..self.blocks[s] {
                let stride = if b == 0 { STAGE_STRIDE } else { 1 };
                plan.push(BlockSpec {
                    prefix: format!("s{s}.b{b}"),
                    cin,
                    cout: self.widths[s],
                    stride,
                    attention: self.attention_stages[s],
                });
                cin = self.widths[s];
            }
        }
        plan
    }
}

#[derive(Debug, Clone)]
struct BlockSpec {
    prefix: String,
    cin: usize,
    cout: usize,
    stride: usize,
    attention: bool,
}

impl BlockSpec {
    fn has_identity(&self) -> bool {
        self.cin == self.cout && self.stride == 1
    }
}

/// Attention operator and ReLU after the block sum `s` (shared by both forms).
fn block_tail(b: &mut GraphBuilder, spec: &BlockSpec, s: &Value) -> Value {
    let p = &spec.prefix;
    if spec.attention {
        let g = b.conv(&format!("{p}.att_g"), s, 1, 1, 1, 1, true);
        let a = b.sigmoid(&format!("{p}.att_sigmoid"), &g);
        let m = b.mul(&format!("{p}.att_mul"), s, &a);
        let t = b.add(&format!("{p}.att_add"), s, &m);
        b.relu(&format!("{p}.relu"), &t)
    } else {
        b.relu(&format!("{p}.relu"), s)
    }
}

fn head(b: &mut GraphBuilder, params: &EffiVggParams, x: &Value) -> Value {
    let g = b.gem("head.gem", x, params.gem_p);
    let f = b.flatten("head.flatten", &g, x.channels);
    let z = b.gemm("head.proj", &f, params.descriptor_dim);
    let d = b.l2_normalize(OUTPUT_NAME, &z);
    b.output(&d);
    d
}

/// Names of the stage outputs (the last block's ReLU of every stage), in
/// stage order: stage `s` has `widths[s]` channels at stride
/// `STAGE_STRIDE^(s+1)`. The same in the training and the deploy graph.
pub fn stage_output_names(params: &EffiVggParams) -> [String; STAGES] {
    std::array::from_fn(|s| format!("s{s}.b{}.relu", params.blocks[s].saturating_sub(1)))
}

/// The training-time (multi-branch) graph with seeded initial parameters.
pub fn build_train(params: &EffiVggParams, seed: u64) -> Result<Graph> {
    params.validate()?;
    let mut b = GraphBuilder::new("effivgg-train", seed, params.contract());
    let mut x = b.input(INPUT_NAME, IMAGE_CHANNELS);
    for spec in params.block_plan() {
        let p = &spec.prefix;
        let c3 = b.conv(
            &format!("{p}.conv3"),
            &x,
            spec.cout,
            K3,
            spec.stride,
            1,
            false,
        );
        let n3 = b.batch_norm(&format!("{p}.bn3"), &c3);
        let c1 = b.conv(
            &format!("{p}.conv1"),
            &x,
            spec.cout,
            1,
            spec.stride,
            1,
            false,
        );
        let n1 = b.batch_norm(&format!("{p}.bn1"), &c1);
        let mut s = b.add(&format!("{p}.sum"), &n3, &n1);
        if spec.has_identity() {
            let id = b.batch_norm(&format!("{p}.bnid"), &x);
            s = b.add(&format!("{p}.sum_id"), &s, &id);
        }
        x = block_tail(&mut b, &spec, &s);
    }
    head(&mut b, params, &x);
    Ok(b.finish()?)
}

/// The deploy graph skeleton (fused blocks) with seeded placeholder
/// parameters: fill them from a trained deploy model (e.g. its ONNX
/// initializers) or with [`reparameterize`].
pub fn build_deploy_skeleton(params: &EffiVggParams) -> Result<Graph> {
    let mut b = GraphBuilder::new("effivgg-deploy", 0, params.contract());
    let mut x = b.input(INPUT_NAME, IMAGE_CHANNELS);
    for spec in params.block_plan() {
        let s = b.conv(
            &format!("{}.conv", spec.prefix),
            &x,
            spec.cout,
            K3,
            spec.stride,
            1,
            true,
        );
        x = block_tail(&mut b, &spec, &s);
    }
    head(&mut b, params, &x);
    Ok(b.finish()?)
}

/// A branch kernel with its BN folded in, as f64 `[out, in/groups, 3, 3]`
/// plus bias `[out]`.
struct Folded {
    kernel: Vec<f64>,
    bias: Vec<f64>,
}

fn graph_err(g: &Graph, reason: String) -> Error {
    Error::Graph {
        graph: g.name.clone(),
        reason,
    }
}

fn node_op<'a>(g: &'a Graph, name: &str) -> Result<&'a Op> {
    g.nodes
        .iter()
        .find(|n| n.name == name)
        .map(|n| &n.op)
        .ok_or_else(|| {
            graph_err(
                g,
                format!("node {name} missing: not an EffiVGG training graph"),
            )
        })
}

fn param<'a>(g: &'a Graph, name: &str) -> Result<&'a Tensor> {
    g.params
        .get(name)
        .ok_or_else(|| graph_err(g, format!("parameter {name} missing")))
}

/// BN scale `t = gamma / sqrt(var + eps)` and shift `beta - mean t`, per channel.
fn bn_fold(g: &Graph, bn_node: &str, channels: usize) -> Result<(Vec<f64>, Vec<f64>)> {
    let Op::BatchNorm {
        scale,
        bias,
        mean,
        var,
        eps,
        ..
    } = node_op(g, bn_node)?
    else {
        return Err(graph_err(g, format!("node {bn_node} is not a batch norm")));
    };
    let (s, b, m, v) = (
        param(g, scale)?,
        param(g, bias)?,
        param(g, mean)?,
        param(g, var)?,
    );
    if [s, b, m, v].iter().any(|t| t.len() != channels) {
        return Err(graph_err(
            g,
            format!("batch norm {bn_node}: expected {channels} channels"),
        ));
    }
    let mut t = Vec::with_capacity(channels);
    let mut shift = Vec::with_capacity(channels);
    for c in 0..channels {
        let tc = f64::from(s.data[c]) / (f64::from(v.data[c]) + f64::from(*eps)).sqrt();
        t.push(tc);
        shift.push(f64::from(b.data[c]) - f64::from(m.data[c]) * tc);
    }
    Ok((t, shift))
}

/// Conv branch `conv_node` (kernel 1 or 3, no bias) followed by `bn_node`,
/// as a folded 3x3 kernel. Returns the kernel, stride and groups.
fn fold_conv_branch(
    g: &Graph,
    conv_node: &str,
    bn_node: &str,
    spec: &BlockSpec,
) -> Result<(Folded, usize, usize)> {
    let Op::Conv {
        weight,
        bias,
        stride,
        groups,
        padding,
    } = node_op(g, conv_node)?
    else {
        return Err(graph_err(
            g,
            format!("node {conv_node} is not a convolution"),
        ));
    };
    let w = param(g, weight)?;
    let (cout, cig, k) = match w.shape.as_slice() {
        &[o, i, kh, kw] if kh == kw => (o, i, kh),
        s => {
            return Err(graph_err(
                g,
                format!("conv {conv_node}: weight shape {s:?}"),
            ));
        }
    };
    if cout != spec.cout || cig * groups != spec.cin || !(k == 1 || k == K3) || *padding != k / 2 {
        return Err(graph_err(
            g,
            format!(
                "conv {conv_node}: weight {:?}, groups {groups}, padding {padding} do not fit a \
                 {}->{} block",
                w.shape, spec.cin, spec.cout
            ),
        ));
    }
    let (t, mut shift) = bn_fold(g, bn_node, cout)?;
    if let Some(bname) = bias {
        let bt = param(g, bname)?;
        for (o, sh) in shift.iter_mut().enumerate() {
            *sh += f64::from(bt.data[o]) * t[o];
        }
    }
    let mut kernel = vec![0.0f64; cout * cig * K3 * K3];
    let off = (K3 - k) / 2; // 1x1 goes to the centre tap
    for (o, &to) in t.iter().enumerate() {
        for i in 0..cig {
            for y in 0..k {
                for x in 0..k {
                    let src = ((o * cig + i) * k + y) * k + x;
                    let dst = ((o * cig + i) * K3 + y + off) * K3 + x + off;
                    kernel[dst] = f64::from(w.data[src]) * to;
                }
            }
        }
    }
    Ok((
        Folded {
            kernel,
            bias: shift,
        },
        *stride,
        *groups,
    ))
}

/// The identity branch `bn_node` as a folded 3x3 kernel: 1 at the centre of
/// output channel `i`, input channel `i mod (C / groups)`.
fn fold_identity(g: &Graph, bn_node: &str, channels: usize, groups: usize) -> Result<Folded> {
    let (t, shift) = bn_fold(g, bn_node, channels)?;
    let cig = channels / groups;
    let mut kernel = vec![0.0f64; channels * cig * K3 * K3];
    for (o, &to) in t.iter().enumerate() {
        let i = o % cig;
        kernel[((o * cig + i) * K3 + CENTRE) * K3 + CENTRE] = to;
    }
    Ok(Folded {
        kernel,
        bias: shift,
    })
}

/// Fuses a training graph from [`build_train`] (with `params`) into the
/// deploy graph: each block is one 3x3 conv with bias followed by the
/// attention operator; every other parameter is copied. Same inputs,
/// outputs and contract.
pub fn reparameterize(train: &Graph, params: &EffiVggParams) -> Result<Graph> {
    params.validate()?;
    train.validate()?;
    let mut deploy = build_deploy_skeleton(params)?;
    let mut fused = std::collections::BTreeSet::new();
    for spec in params.block_plan() {
        let p = &spec.prefix;
        let (f3, s3, g3) =
            fold_conv_branch(train, &format!("{p}.conv3"), &format!("{p}.bn3"), &spec)?;
        let (f1, s1, g1) =
            fold_conv_branch(train, &format!("{p}.conv1"), &format!("{p}.bn1"), &spec)?;
        if s3 != spec.stride || s1 != spec.stride || g3 != g1 {
            return Err(graph_err(
                train,
                format!("block {p}: branch strides {s3}/{s1} or groups {g3}/{g1} differ"),
            ));
        }
        let mut branches = vec![f3, f1];
        if spec.has_identity() {
            branches.push(fold_identity(train, &format!("{p}.bnid"), spec.cout, g3)?);
        }
        let klen = branches[0].kernel.len();
        let kernel: Vec<f32> = (0..klen)
            .map(|j| branches.iter().map(|b| b.kernel[j]).sum::<f64>() as f32)
            .collect();
        let bias: Vec<f32> = (0..spec.cout)
            .map(|o| branches.iter().map(|b| b.bias[o]).sum::<f64>() as f32)
            .collect();
        let wname = format!("{p}.conv.weight");
        let bname = format!("{p}.conv.bias");
        let cig = spec.cin / g3;
        let wt = Tensor::new(vec![spec.cout, cig, K3, K3], kernel)?;
        // The skeleton uses groups = 1; carry the training graph's groups.
        for node in &mut deploy.nodes {
            if node.name == format!("{p}.conv")
                && let Op::Conv { groups, .. } = &mut node.op
            {
                *groups = g3;
            }
        }
        deploy.params.insert(wname.clone(), wt);
        deploy
            .params
            .insert(bname.clone(), Tensor::new(vec![spec.cout], bias)?);
        fused.insert(wname);
        fused.insert(bname);
    }
    let names: Vec<String> = deploy.params.keys().cloned().collect();
    for name in names {
        if fused.contains(&name) {
            continue;
        }
        let src = param(train, &name)?;
        let dst_shape = deploy.params.get(&name).map(|t| t.shape.clone());
        if dst_shape.as_ref() != Some(&src.shape) {
            return Err(graph_err(
                train,
                format!(
                    "parameter {name}: shape {:?}, deploy graph needs {dst_shape:?}",
                    src.shape
                ),
            ));
        }
        deploy.params.insert(name, src.clone());
    }
    deploy.validate()?;
    Ok(deploy)
}

/// Expected trainable-parameter counts `(train, deploy)` computed from the
/// architecture alone (buffers excluded).
pub fn expected_param_counts(params: &EffiVggParams) -> (usize, usize) {
    let (mut train, mut deploy) = (0, 0);
    for spec in params.block_plan() {
        let (ci, co) = (spec.cin, spec.cout);
        // conv3 + bn3 (gamma, beta) + conv1 + bn1 (+ identity bn)
        train += co * ci * K3 * K3 + 2 * co + co * ci + 2 * co;
        if spec.has_identity() {
            train += 2 * co;
        }
        deploy += co * ci * K3 * K3 + co;
        if spec.attention {
            let att = co + 1;
            train += att;
            deploy += att;
        }
    }
    let last = params.widths[STAGES - 1];
    let head = params.descriptor_dim * last + params.descriptor_dim;
    (train + head, deploy + head)
}

#[cfg(test)]
mod tests {
    use super::*;
    use skyloc_nn::reference;
    use skyloc_nn::rng::SplitMix64;

    fn small() -> EffiVggParams {
        EffiVggParams {
            widths: [4, 8, 8, 16],
            blocks: [1, 2, 2, 1],
            attention_stages: [false, true, true, false],
            descriptor_dim: 8,
            gem_p: 3.0,
            input_multiple: 32,
        }
    }

    /// Random BN statistics and affine parameters, random attention bias.
    fn randomise_bn(g: &mut Graph, seed: u64) {
        let mut rng = SplitMix64::new(seed);
        let bn: Vec<(String, String, String, String)> = g
            .nodes
            .iter()
            .filter_map(|n| match &n.op {
                Op::BatchNorm {
                    scale,
                    bias,
                    mean,
                    var,
                    ..
                } => Some((scale.clone(), bias.clone(), mean.clone(), var.clone())),
                _ => None,
            })
            .collect();
        for (s, b, m, v) in bn {
            for e in &mut g.params.get_mut(&s).unwrap().data {
                *e = (0.5 + rng.uniform()) as f32;
            }
            for e in &mut g.params.get_mut(&b).unwrap().data {
                *e = (rng.normal() * 0.3) as f32;
            }
            for e in &mut g.params.get_mut(&m).unwrap().data {
                *e = (rng.normal() * 0.3) as f32;
            }
            for e in &mut g.params.get_mut(&v).unwrap().data {
                *e = (0.3 + rng.uniform()) as f32;
            }
        }
        for (name, t) in &mut g.params {
            if name.ends_with("att_g.bias") || name == "head.proj.bias" {
                for e in &mut t.data {
                    *e = (rng.normal() * 0.2) as f32;
                }
            }
        }
    }

    fn random_image(seed: u64, shape: Vec<usize>) -> Tensor {
        let mut rng = SplitMix64::new(seed);
        let n = shape.iter().product();
        let data = (0..n).map(|_| (rng.normal()) as f32).collect();
        Tensor { shape, data }
    }

    fn with_output(g: &Graph, out: &str) -> Graph {
        let mut g = g.clone();
        g.outputs.push(out.to_owned());
        g
    }

    #[test]
    fn fused_matches_multi_branch_in_eval_mode() {
        let p = small();
        let mut train = build_train(&p, 7).unwrap();
        randomise_bn(&mut train, 99);
        let deploy = reparameterize(&train, &p).unwrap();
        assert_eq!(deploy.inputs, train.inputs);
        assert_eq!(deploy.outputs, train.outputs);
        assert_eq!(deploy.contract, train.contract);
        let x = random_image(3, vec![1, 3, 64, 64]);
        // Compare the last backbone feature map too: the descriptor is
        // normalised, which would hide scale errors.
        let feat = "s3.b0.relu";
        let a = reference::run(&with_output(&train, feat), std::slice::from_ref(&x)).unwrap();
        let b = reference::run(&with_output(&deploy, feat), &[x]).unwrap();
        assert_eq!(a[0].shape, vec![1, 8]);
        let d_desc = a[0].max_abs_diff(&b[0]).unwrap();
        let d_feat = a[1].max_abs_diff(&b[1]).unwrap();
        let scale = a[1].data.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        eprintln!("descriptor max diff {d_desc:e}, feature max diff {d_feat:e} (max |f| {scale})");
        assert!(d_desc < 1e-4, "descriptor diff {d_desc}");
        assert!(d_feat < 1e-4 * scale.max(1.0), "feature diff {d_feat}");
        assert!(scale > 1e-3, "degenerate features");
    }

    #[test]
    fn fusion_detects_a_wrong_fold() {
        // The test above must be able to fail: break one identity BN stat
        // in the training graph after fusing and the outputs must differ.
        let p = small();
        let mut train = build_train(&p, 5).unwrap();
        randomise_bn(&mut train, 1);
        let deploy = reparameterize(&train, &p).unwrap();
        train
            .params
            .get_mut("s1.b1.bnid.running_mean")
            .unwrap()
            .data[0] += 0.5;
        let x = random_image(4, vec![1, 3, 32, 32]);
        let feat = "s1.b1.relu";
        let a = reference::run(&with_output(&train, feat), std::slice::from_ref(&x)).unwrap();
        let b = reference::run(&with_output(&deploy, feat), &[x]).unwrap();
        assert!(a[1].max_abs_diff(&b[1]).unwrap() > 1e-2);
    }

    #[test]
    fn deploy_graph_has_one_conv_per_block_and_no_batch_norm() {
        let p = small();
        let train = build_train(&p, 1).unwrap();
        let deploy = reparameterize(&train, &p).unwrap();
        assert!(
            !deploy
                .nodes
                .iter()
                .any(|n| matches!(n.op, Op::BatchNorm { .. }))
        );
        assert!(deploy.buffers.is_empty());
        let n_blocks: usize = p.blocks.iter().sum();
        let convs3 = deploy
            .nodes
            .iter()
            .filter(|n| n.name.ends_with(".conv"))
            .count();
        assert_eq!(convs3, n_blocks);
        let att = deploy
            .nodes
            .iter()
            .filter(|n| matches!(n.op, Op::Sigmoid))
            .count();
        assert_eq!(att, 4); // stages 1 and 2, two blocks each
        let bn_train = train
            .nodes
            .iter()
            .filter(|n| matches!(n.op, Op::BatchNorm { .. }))
            .count();
        // 2 per block, + identity in s1.b1 and s2.b1 (stride 1, in == out)
        assert_eq!(bn_train, 2 * n_blocks + 2);
    }

    #[test]
    fn parameter_counts_match_the_architecture() {
        for p in [small(), EffiVggParams::default()] {
            let train = build_train(&p, 2).unwrap();
            let deploy = reparameterize(&train, &p).unwrap();
            let (et, ed) = expected_param_counts(&p);
            assert_eq!(train.param_count(), et);
            assert_eq!(deploy.param_count(), ed);
            assert!(deploy.param_count() < train.param_count());
        }
        // Hand count for the default: block 0 (3->16, s2): 16*3*9 + 32 + 16*3 + 32
        let p = EffiVggParams::default();
        let (t, d) = expected_param_counts(&p);
        eprintln!("default EffiVGG params: train {t}, deploy {d}");
        let b0_train = 16 * 27 + 32 + 48 + 32;
        let b0_deploy = 16 * 27 + 16;
        let train = build_train(&p, 2).unwrap();
        let first: usize = train
            .params
            .iter()
            .filter(|(k, _)| k.starts_with("s0.b0.") && !train.buffers.contains(*k))
            .map(|(_, v)| v.len())
            .sum();
        assert_eq!(first, b0_train);
        let deploy = reparameterize(&train, &p).unwrap();
        let first_d: usize = deploy
            .params
            .iter()
            .filter(|(k, _)| k.starts_with("s0.b0."))
            .map(|(_, v)| v.len())
            .sum();
        assert_eq!(first_d, b0_deploy);
    }

    #[test]
    fn bad_params_and_foreign_graphs_are_rejected() {
        let mut p = small();
        p.input_multiple = 24;
        assert!(build_train(&p, 1).is_err());
        let mut p = small();
        p.blocks[2] = 0;
        assert!(build_train(&p, 1).is_err());
        // A graph built with other widths cannot be fused with these params.
        let train = build_train(&small(), 1).unwrap();
        let mut other = small();
        other.widths[1] = 12;
        let e = reparameterize(&train, &other).unwrap_err().to_string();
        assert!(e.contains("s1.b0"), "{e}");
    }

    #[test]
    fn grouped_identity_uses_the_modulo_rule() {
        // Direct check of the index rule on a hand-made BN: C = 4, groups = 2.
        let p = small();
        let mut g = build_train(&p, 1).unwrap();
        let name = "s1.b1.bnid";
        g.params
            .get_mut(&format!("{name}.weight"))
            .unwrap()
            .data
            .fill(2.0);
        let f = fold_identity(&g, name, 8, 2).unwrap();
        // kernel [8, 4, 3, 3]; channel o=5 -> input 5 mod 4 = 1
        let idx = ((5 * 4 + 1) * 3 + 1) * 3 + 1;
        assert!((f.kernel[idx] - 2.0 / (1.0f64 + 1e-5).sqrt()).abs() < 1e-6);
        assert_eq!(f.kernel.iter().filter(|v| **v != 0.0).count(), 8);
    }
}

//! [`CandleGraph`]: a [`Graph`] interpreted with candle, one [`Var`] per
//! parameter and buffer, so that gradients flow to every trainable value.

use std::collections::BTreeMap;

use candle_core::{Device, Tensor as CTensor, Var};

use super::{from_candle, to_candle};
use crate::graph::{Graph, Op};
use crate::tensor::Tensor;
use crate::{Error, Result};

/// candle results as skyloc-nn results.
pub(crate) trait CandleResult<T> {
    /// Maps a candle error to [`Error::Train`].
    fn tr(self) -> Result<T>;
}

impl<T> CandleResult<T> for candle_core::Result<T> {
    fn tr(self) -> Result<T> {
        self.map_err(Error::train)
    }
}

/// Weight of the nearer source sample in half-pixel 2x bilinear upsampling.
const UPSAMPLE_NEAR: f64 = 0.75;
/// Weight of the farther source sample in half-pixel 2x bilinear upsampling.
const UPSAMPLE_FAR: f64 = 0.25;

/// A [`Graph`] with one candle [`Var`] per parameter and buffer (CPU).
#[derive(Debug)]
pub struct CandleGraph {
    /// The structure; its `params` are refreshed from the vars on export.
    graph: Graph,
    /// Every parameter and buffer by name.
    vars: BTreeMap<String, Var>,
    device: Device,
}

impl CandleGraph {
    /// Validates `graph` and copies every parameter and buffer into a
    /// candle [`Var`] on the CPU.
    pub fn new(graph: &Graph) -> Result<Self> {
        graph.validate()?;
        let device = Device::Cpu;
        let vars = graph
            .params
            .iter()
            .map(|(k, t)| Ok((k.clone(), Var::from_tensor(&to_candle(t, &device)?).tr()?)))
            .collect::<Result<BTreeMap<_, _>>>()?;
        Ok(Self {
            graph: graph.clone(),
            vars,
            device,
        })
    }

    /// The device (always the CPU).
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The graph structure (its `params` are the initial values; use
    /// [`CandleGraph::to_graph`] for the current ones).
    pub fn structure(&self) -> &Graph {
        &self.graph
    }

    fn err(&self, reason: String) -> Error {
        Error::Graph {
            graph: self.graph.name.clone(),
            reason,
        }
    }

    /// The current value of parameter or buffer `name` (part of the
    /// autograd graph: a loss may use parameters that no node reads, such
    /// as a learnable temperature).
    pub fn parameter(&self, name: &str) -> Result<&CTensor> {
        self.var(name)
    }

    fn var(&self, name: &str) -> Result<&CTensor> {
        self.vars
            .get(name)
            .map(Var::as_tensor)
            .ok_or_else(|| self.err(format!("parameter {name} missing")))
    }

    fn buffer(&self, name: &str) -> Result<&Var> {
        self.vars
            .get(name)
            .ok_or_else(|| self.err(format!("buffer {name} missing")))
    }

    /// Runs the graph on `inputs` (in [`Graph::inputs`] order) and returns
    /// the outputs in [`Graph::outputs`] order. With `train`, batch norm uses
    /// the batch statistics (biased variance) and updates its running
    /// statistics (unbiased variance, momentum, as PyTorch), detached from
    /// the autograd graph; without, it uses the running statistics.
    pub fn forward(&self, inputs: &[CTensor], train: bool) -> Result<Vec<CTensor>> {
        let g = &self.graph;
        if inputs.len() != g.inputs.len() {
            return Err(self.err(format!(
                "{} inputs given, {} expected",
                inputs.len(),
                g.inputs.len()
            )));
        }
        let mut values: BTreeMap<&str, CTensor> = BTreeMap::new();
        for ((name, channels), t) in g.inputs.iter().zip(inputs) {
            if t.rank() < 2 || t.dims()[1] != *channels {
                return Err(self.err(format!(
                    "input {name}: expected {channels} channels, got shape {:?}",
                    t.dims()
                )));
            }
            values.insert(name.as_str(), t.clone());
        }
        for node in &g.nodes {
            let args = node
                .inputs
                .iter()
                .map(|i| {
                    values
                        .get(i.as_str())
                        .ok_or_else(|| self.err(format!("value {i} missing")))
                })
                .collect::<Result<Vec<_>>>()?;
            let x = args[0];
            let out = match &node.op {
                Op::Conv {
                    weight,
                    bias,
                    stride,
                    padding,
                    groups,
                } => {
                    let y = x
                        .conv2d(self.var(weight)?, *padding, *stride, 1, *groups)
                        .tr()?;
                    match bias {
                        Some(b) => y.broadcast_add(&channel(self.var(b)?)?).tr()?,
                        None => y,
                    }
                }
                Op::BatchNorm {
                    scale,
                    bias,
                    mean,
                    var,
                    eps,
                    momentum,
                } => self.batch_norm(x, [scale, bias, mean, var], *eps, *momentum, train)?,
                Op::Relu => x.relu().tr()?,
                Op::Sigmoid => sigmoid(x)?,
                Op::Clip { min, max } => x.clamp(f64::from(*min), f64::from(*max)).tr()?,
                Op::Add => x.broadcast_add(args[1]).tr()?,
                Op::Mul => x.broadcast_mul(args[1]).tr()?,
                Op::AvgPool { kernel, stride } => avg_pool(x, *kernel, *stride)?,
                Op::GlobalAvgPool => global_mean(x)?,
                Op::Upsample2x => upsample2x(x)?,
                Op::Flatten => x.flatten_from(1).tr()?,
                Op::Gemm { weight, bias } => {
                    let w = self.var(weight)?;
                    x.matmul(&w.t().tr()?)
                        .tr()?
                        .broadcast_add(self.var(bias)?)
                        .tr()?
                }
                Op::L2Normalize { eps } => {
                    let norm = x
                        .sqr()
                        .tr()?
                        .sum_keepdim(1)
                        .tr()?
                        .sqrt()
                        .tr()?
                        .maximum(f64::from(*eps))
                        .tr()?;
                    x.broadcast_div(&norm).tr()?
                }
                Op::Gem { p, eps } => {
                    let pw = f64::from(*p);
                    let pooled = global_mean(&x.maximum(f64::from(*eps)).tr()?.powf(pw).tr()?)?;
                    pooled.powf(1.0 / pw).tr()?
                }
                Op::Concat { axis } => CTensor::cat(&args, *axis).tr()?,
            };
            values.insert(node.output.as_str(), out);
        }
        g.outputs
            .iter()
            .map(|o| {
                values
                    .get(o.as_str())
                    .cloned()
                    .ok_or_else(|| self.err(format!("output {o} missing")))
            })
            .collect()
    }

    fn batch_norm(
        &self,
        x: &CTensor,
        [scale, bias, mean, var]: [&String; 4],
        eps: f32,
        momentum: f32,
        train: bool,
    ) -> Result<CTensor> {
        let (n, _c, h, w) = x.dims4().tr()?;
        let count = n * h * w;
        let (mu, sigma2) = if train {
            if count < 2 {
                return Err(self.err(format!(
                    "batch norm over {count} value(s) per channel in training"
                )));
            }
            let mu = x.mean_keepdim(vec![0, 2, 3]).tr()?;
            let centred = x.broadcast_sub(&mu).tr()?;
            let var_b = centred.sqr().tr()?.mean_keepdim(vec![0, 2, 3]).tr()?;
            // Running statistics, detached: new = (1 - m) old + m batch.
            let m = f64::from(momentum);
            let unbiased = count as f64 / (count - 1) as f64;
            let (rm, rv) = (self.buffer(mean)?, self.buffer(var)?);
            let bm = mu.detach().flatten_all().tr()?;
            let bv = var_b
                .detach()
                .flatten_all()
                .tr()?
                .affine(unbiased, 0.0)
                .tr()?;
            let new_m =
                (rm.as_tensor().affine(1.0 - m, 0.0).tr()? + bm.affine(m, 0.0).tr()?).tr()?;
            let new_v =
                (rv.as_tensor().affine(1.0 - m, 0.0).tr()? + bv.affine(m, 0.0).tr()?).tr()?;
            rm.set(&new_m.detach()).tr()?;
            rv.set(&new_v.detach()).tr()?;
            (mu, var_b)
        } else {
            (
                channel(self.buffer(mean)?.as_tensor())?,
                channel(self.buffer(var)?.as_tensor())?,
            )
        };
        let inv = (sigma2 + f64::from(eps)).tr()?.sqrt().tr()?.recip().tr()?;
        x.broadcast_sub(&mu)
            .tr()?
            .broadcast_mul(&inv)
            .tr()?
            .broadcast_mul(&channel(self.var(scale)?)?)
            .tr()?
            .broadcast_add(&channel(self.var(bias)?)?)
            .tr()
    }

    /// The trainable parameters (buffers excluded), sorted by name.
    pub fn trainable(&self) -> Vec<(String, Var)> {
        self.vars
            .iter()
            .filter(|(k, _)| !self.graph.buffers.contains(*k))
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect()
    }

    /// The graph with the current parameter and buffer values (export this).
    pub fn to_graph(&self) -> Result<Graph> {
        let mut g = self.graph.clone();
        g.params = self.params()?;
        Ok(g)
    }

    /// Replaces every parameter and buffer; the names and shapes must match
    /// the graph's exactly.
    pub fn load_params(&mut self, params: &BTreeMap<String, Tensor>) -> Result<()> {
        for k in params.keys() {
            if !self.vars.contains_key(k) {
                return Err(self.err(format!("unknown parameter {k}")));
            }
        }
        for (k, v) in &self.vars {
            let t = params
                .get(k)
                .ok_or_else(|| self.err(format!("parameter {k} not given")))?;
            if t.shape.as_slice() != v.dims() {
                return Err(self.err(format!(
                    "parameter {k}: shape {:?}, expected {:?}",
                    t.shape,
                    v.dims()
                )));
            }
        }
        for (k, v) in &self.vars {
            if let Some(t) = params.get(k) {
                v.set(&to_candle(t, &self.device)?).tr()?;
            }
        }
        Ok(())
    }

    /// Every parameter and buffer with its current value.
    pub fn params(&self) -> Result<BTreeMap<String, Tensor>> {
        self.vars
            .iter()
            .map(|(k, v)| Ok((k.clone(), from_candle(v.as_tensor())?)))
            .collect()
    }
}

/// `[C]` as `[1, C, 1, 1]`.
fn channel(t: &CTensor) -> Result<CTensor> {
    let c = t.elem_count();
    t.reshape((1, c, 1, 1)).tr()
}

fn sigmoid(x: &CTensor) -> Result<CTensor> {
    (x.neg().tr()?.exp().tr()? + 1.0).tr()?.recip().tr()
}

/// Mean over H and W, `[N,C,1,1]`.
fn global_mean(x: &CTensor) -> Result<CTensor> {
    x.mean_keepdim(vec![2, 3]).tr()
}

/// Average pooling, no padding, floor. candle has no backward for
/// `kernel != stride`; that case is a depthwise convolution with a constant
/// kernel.
fn avg_pool(x: &CTensor, kernel: usize, stride: usize) -> Result<CTensor> {
    if kernel == stride {
        return x.avg_pool2d_with_stride(kernel, stride).tr();
    }
    let c = x.dim(1).tr()?;
    let k = CTensor::ones((c, 1, kernel, kernel), x.dtype(), x.device())
        .tr()?
        .affine(1.0 / (kernel * kernel) as f64, 0.0)
        .tr()?;
    x.conv2d(&k, 0, stride, 1, c).tr()
}

/// Half-pixel 2x bilinear upsampling along `dim` with edge clamping: output
/// `2i` is `0.75 x[i] + 0.25 x[i-1]`, output `2i+1` is `0.75 x[i] + 0.25 x[i+1]`.
fn upsample_axis(x: &CTensor, dim: usize) -> Result<CTensor> {
    let len = x.dim(dim).tr()?;
    let padded = x.pad_with_same(dim, 1, 1).tr()?;
    let prev = padded.narrow(dim, 0, len).tr()?;
    let next = padded.narrow(dim, 2, len).tr()?;
    let near = x.affine(UPSAMPLE_NEAR, 0.0).tr()?;
    let even = (&near + prev.affine(UPSAMPLE_FAR, 0.0).tr()?).tr()?;
    let odd = (&near + next.affine(UPSAMPLE_FAR, 0.0).tr()?).tr()?;
    let mut dims = x.dims().to_vec();
    dims[dim] *= 2;
    CTensor::stack(&[even, odd], dim + 1)
        .tr()?
        .reshape(dims)
        .tr()
}

/// Bilinear 2x upsampling of NCHW, half-pixel centres, edge-clamped
/// (PyTorch `align_corners=False`), built from differentiable ops.
fn upsample2x(x: &CTensor) -> Result<CTensor> {
    let _ = x.dims4().tr()?;
    upsample_axis(&upsample_axis(x, 2)?, 3)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::contract::{CONTRACT_VERSION, ModelContract};
    use crate::graph::GraphBuilder;
    use crate::rng::SplitMix64;

    pub(crate) fn contract() -> ModelContract {
        ModelContract {
            version: CONTRACT_VERSION,
            task: "test".into(),
            architecture: "test".into(),
            inputs: Vec::new(),
            outputs: Vec::new(),
            extra: serde_json::Value::Null,
        }
    }

    pub(crate) fn random(shape: Vec<usize>, seed: u64) -> Tensor {
        let mut r = SplitMix64::new(seed);
        let n = shape.iter().product();
        Tensor {
            shape,
            data: (0..n).map(|_| r.normal() as f32).collect(),
        }
    }

    /// A graph that uses every op.
    fn all_ops() -> Graph {
        let mut b = GraphBuilder::new("all", 3, contract());
        let x = b.input("x", 3);
        let c1 = b.conv("c1", &x, 4, 3, 1, 1, true);
        let bn = b.batch_norm("bn", &c1);
        let r1 = b.relu("r1", &bn);
        let d = b.conv("dw", &r1, 4, 3, 2, 4, false);
        let s = b.sigmoid("sig", &d);
        let cl = b.clip("clip", &d, -0.5, 0.5);
        let sp = b.conv("sp", &r1, 1, 1, 1, 1, true);
        let a = b.add("add", &r1, &sp);
        let g = b.global_avg_pool("gap", &a);
        let m = b.mul("mul", &a, &g);
        let p1 = b.avg_pool("p1", &m, 2, 2);
        let p2 = b.avg_pool("p2", &m, 3, 1);
        let u = b.upsample2x("up", &p1);
        let cat = b.concat("cat", &[&u, &m]);
        let gem = b.gem("gem", &cat, 3.0);
        let f = b.flatten("flat", &gem, 8);
        let fc = b.gemm("fc", &f, 5);
        let l2 = b.l2_normalize("l2", &fc);
        for o in [&s, &cl, &p2, &l2, &cat] {
            b.output(o);
        }
        // Non-trivial values everywhere.
        for (name, seed) in [
            ("bn.weight", 11),
            ("bn.bias", 12),
            ("bn.running_mean", 13),
            ("c1.bias", 14),
            ("sp.bias", 15),
            ("fc.bias", 16),
        ] {
            if let Some(p) = b.param_mut(name) {
                *p = random(p.shape.clone(), seed);
            }
        }
        if let Some(v) = b.param_mut("bn.running_var") {
            v.data = vec![0.5, 1.5, 2.0, 0.25];
        }
        b.finish().unwrap()
    }

    #[test]
    fn train_forward_every_op_matches_reference() {
        let g = all_ops();
        let x = random(vec![2, 3, 6, 6], 7);
        let want = crate::reference::run(&g, std::slice::from_ref(&x)).unwrap();
        let cg = CandleGraph::new(&g).unwrap();
        let got = cg
            .forward(&[to_candle(&x, cg.device()).unwrap()], false)
            .unwrap();
        assert_eq!(got.len(), want.len());
        for (o, (gt, w)) in got.iter().zip(&want).enumerate() {
            let gt = from_candle(gt).unwrap();
            let d = gt.max_abs_diff(w).unwrap();
            assert!(d < 1e-4, "output {o}: max diff {d}");
        }
        // Eval mode leaves the buffers alone; export equals the input graph.
        assert_eq!(cg.to_graph().unwrap(), g);
    }

    #[test]
    fn train_gradients_reach_every_parameter() {
        let g = all_ops();
        let cg = CandleGraph::new(&g).unwrap();
        let x = to_candle(&random(vec![2, 3, 6, 6], 8), cg.device()).unwrap();
        let outs = cg.forward(&[x], true).unwrap();
        let mut loss = outs[0].sum_all().unwrap();
        for o in &outs[1..] {
            loss = (loss + o.sqr().unwrap().sum_all().unwrap()).unwrap();
        }
        let grads = loss.backward().unwrap();
        let names: Vec<String> = cg.trainable().into_iter().map(|(n, _)| n).collect();
        assert_eq!(names.len(), g.params.len() - g.buffers.len());
        assert!(names.windows(2).all(|w| w[0] < w[1]), "sorted");
        for (n, v) in cg.trainable() {
            let gr = grads
                .get(v.as_tensor())
                .unwrap_or_else(|| panic!("no grad for {n}"));
            let a = from_candle(gr).unwrap();
            assert!(a.data.iter().all(|v| v.is_finite()), "{n}");
            assert!(a.data.iter().any(|v| *v != 0.0), "{n} has a zero gradient");
        }
    }

    #[test]
    fn train_batch_norm_train_mode_like_pytorch() {
        let mut b = GraphBuilder::new("bn", 1, contract());
        let x = b.input("x", 2);
        let y = b.batch_norm("bn", &x);
        b.output(&y);
        b.param_mut("bn.weight").unwrap().data = vec![2.0, 0.5];
        b.param_mut("bn.bias").unwrap().data = vec![0.1, -1.0];
        b.param_mut("bn.running_mean").unwrap().data = vec![0.3, -0.2];
        b.param_mut("bn.running_var").unwrap().data = vec![1.5, 0.7];
        let g = b.finish().unwrap();
        let xt = random(vec![3, 2, 2, 2], 5);
        let cg = CandleGraph::new(&g).unwrap();
        let out = cg
            .forward(&[to_candle(&xt, cg.device()).unwrap()], true)
            .unwrap();
        let out = from_candle(&out[0]).unwrap();
        let (n, c, hw) = (3, 2, 4);
        let idx = |ni: usize, ci: usize, s: usize| (ni * c + ci) * hw + s;
        let params = cg.params().unwrap();
        for ci in 0..c {
            let vals: Vec<f64> = (0..n)
                .flat_map(|ni| (0..hw).map(move |s| (ni, s)))
                .map(|(ni, s)| f64::from(xt.data[idx(ni, ci, s)]))
                .collect();
            let cnt = vals.len() as f64;
            let mean = vals.iter().sum::<f64>() / cnt;
            let var_b = vals.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / cnt;
            let var_u = var_b * cnt / (cnt - 1.0);
            let (gamma, beta) = ([2.0, 0.5][ci], [0.1, -1.0][ci]);
            for ni in 0..n {
                for s in 0..hw {
                    let want = (f64::from(xt.data[idx(ni, ci, s)]) - mean)
                        / (var_b + f64::from(crate::graph::BN_EPS)).sqrt()
                        * gamma
                        + beta;
                    let got = f64::from(out.data[idx(ni, ci, s)]);
                    assert!((got - want).abs() < 1e-5, "{got} vs {want}");
                }
            }
            let m = f64::from(crate::graph::BN_MOMENTUM);
            let rm = (1.0 - m) * [0.3, -0.2][ci] + m * mean;
            let rv = (1.0 - m) * [1.5, 0.7][ci] + m * var_u;
            let got_m = f64::from(params["bn.running_mean"].data[ci]);
            let got_v = f64::from(params["bn.running_var"].data[ci]);
            assert!((got_m - rm).abs() < 1e-6, "running mean {got_m} vs {rm}");
            assert!((got_v - rv).abs() < 1e-6, "running var {got_v} vs {rv}");
        }
        // Eval mode uses the (updated) running statistics: matches the reference.
        let g2 = cg.to_graph().unwrap();
        let want = crate::reference::run(&g2, std::slice::from_ref(&xt)).unwrap();
        let ev = cg
            .forward(&[to_candle(&xt, cg.device()).unwrap()], false)
            .unwrap();
        assert!(from_candle(&ev[0]).unwrap().max_abs_diff(&want[0]).unwrap() < 1e-5);
    }

    /// Naive PyTorch `align_corners=False` 2x bilinear upsampling.
    fn naive_upsample(x: &Tensor) -> Tensor {
        let [n, c, h, w] = [x.shape[0], x.shape[1], x.shape[2], x.shape[3]];
        let coord = |o: usize, len: usize| {
            let src = ((o as f64 + 0.5) / 2.0 - 0.5).max(0.0);
            let i0 = (src.floor() as usize).min(len - 1);
            let i1 = (i0 + 1).min(len - 1);
            (i0, i1, src - i0 as f64)
        };
        let mut out = Tensor::zeros(vec![n, c, 2 * h, 2 * w]);
        for p in 0..n * c {
            for oy in 0..2 * h {
                let (y0, y1, fy) = coord(oy, h);
                for ox in 0..2 * w {
                    let (x0, x1, fx) = coord(ox, w);
                    let at = |yy: usize, xx: usize| f64::from(x.data[p * h * w + yy * w + xx]);
                    let v = (1.0 - fy) * ((1.0 - fx) * at(y0, x0) + fx * at(y0, x1))
                        + fy * ((1.0 - fx) * at(y1, x0) + fx * at(y1, x1));
                    out.data[p * 4 * h * w + oy * 2 * w + ox] = v as f32;
                }
            }
        }
        out
    }

    #[test]
    fn train_upsample2x_matches_naive_and_has_a_gradient() {
        for shape in [vec![2, 3, 4, 5], vec![1, 1, 1, 3]] {
            let x = random(shape, 9);
            let want = naive_upsample(&x);
            let xv = Var::from_tensor(&to_candle(&x, &Device::Cpu).unwrap()).unwrap();
            let y = upsample2x(xv.as_tensor()).unwrap();
            let got = from_candle(&y).unwrap();
            assert!(got.max_abs_diff(&want).unwrap() < 1e-6);
            // Every input sample spreads a total weight of 2 per axis.
            let grads = y.sum_all().unwrap().backward().unwrap();
            let gx = from_candle(grads.get(xv.as_tensor()).unwrap()).unwrap();
            assert!(
                gx.data.iter().all(|v| (v - 4.0).abs() < 1e-5),
                "{:?}",
                gx.data
            );
        }
    }

    #[test]
    fn train_load_params_checks_names_and_shapes() {
        let g = all_ops();
        let mut cg = CandleGraph::new(&g).unwrap();
        let mut p = g.params.clone();
        p.get_mut("fc.bias").unwrap().data[0] = 42.0;
        cg.load_params(&p).unwrap();
        assert_eq!(cg.params().unwrap()["fc.bias"].data[0], 42.0);
        let mut bad = p.clone();
        bad.insert("fc.bias".into(), Tensor::zeros(vec![6]));
        assert!(cg.load_params(&bad).is_err());
        let mut missing = p.clone();
        missing.remove("fc.bias");
        assert!(cg.load_params(&missing).is_err());
        let mut extra = p;
        extra.insert("ghost".into(), Tensor::zeros(vec![1]));
        assert!(cg.load_params(&extra).is_err());
        assert!(cg.forward(&[], false).is_err());
    }
}

//! A naive reference interpreter of [`Graph`]s: plain loops, f64
//! accumulation, evaluation mode (batch norm from running statistics).
//!
//! It exists to check the fast engines (tract, ONNX Runtime, candle)
//! against an independent computation, and to test graph transforms such as
//! re-parameterisation. It is slow; use it on small tensors only.

use std::collections::BTreeMap;

use crate::graph::{Graph, Op};
use crate::tensor::Tensor;
use crate::{Error, Result};

fn err(graph: &Graph, reason: String) -> Error {
    Error::Graph {
        graph: graph.name.clone(),
        reason,
    }
}

fn dims4(g: &Graph, t: &Tensor, what: &str) -> Result<[usize; 4]> {
    match t.shape.as_slice() {
        &[n, c, h, w] => Ok([n, c, h, w]),
        s => Err(err(g, format!("{what}: expected NCHW, got {s:?}"))),
    }
}

/// Runs `graph` on `inputs` (in [`Graph::inputs`] order) and returns the
/// outputs in [`Graph::outputs`] order.
pub fn run(graph: &Graph, inputs: &[Tensor]) -> Result<Vec<Tensor>> {
    graph.validate()?;
    if inputs.len() != graph.inputs.len() {
        return Err(err(
            graph,
            format!(
                "{} inputs given, {} expected",
                inputs.len(),
                graph.inputs.len()
            ),
        ));
    }
    let mut values: BTreeMap<&str, Tensor> = BTreeMap::new();
    for ((name, _), t) in graph.inputs.iter().zip(inputs) {
        values.insert(name, t.clone());
    }
    for node in &graph.nodes {
        let args: Vec<&Tensor> = node
            .inputs
            .iter()
            .map(|i| {
                values
                    .get(i.as_str())
                    .ok_or_else(|| err(graph, format!("value {i} missing")))
            })
            .collect::<Result<_>>()?;
        let p = |n: &str| {
            graph
                .params
                .get(n)
                .ok_or_else(|| err(graph, format!("parameter {n} missing")))
        };
        let x = args[0];
        let out = match &node.op {
            Op::Conv {
                weight,
                bias,
                stride,
                padding,
                groups,
            } => conv(
                graph,
                x,
                p(weight)?,
                bias.as_deref().map(p).transpose()?,
                *stride,
                *padding,
                *groups,
            )?,
            Op::BatchNorm {
                scale,
                bias,
                mean,
                var,
                eps,
                ..
            } => {
                let [n, c, h, w] = dims4(graph, x, &node.name)?;
                let (s, b, m, v) = (p(scale)?, p(bias)?, p(mean)?, p(var)?);
                let mut o = x.clone();
                for ni in 0..n {
                    for ci in 0..c {
                        let k = f64::from(s.data[ci])
                            / (f64::from(v.data[ci]) + f64::from(*eps)).sqrt();
                        let base = (ni * c + ci) * h * w;
                        for e in &mut o.data[base..base + h * w] {
                            *e = ((f64::from(*e) - f64::from(m.data[ci])) * k
                                + f64::from(b.data[ci])) as f32;
                        }
                    }
                }
                o
            }
            Op::Relu => map(x, |v| v.max(0.0)),
            Op::Sigmoid => map(x, |v| 1.0 / (1.0 + (-v).exp())),
            Op::Clip { min, max } => map(x, |v| v.clamp(f64::from(*min), f64::from(*max))),
            Op::Add => broadcast(graph, x, args[1], |a, b| a + b)?,
            Op::Mul => broadcast(graph, x, args[1], |a, b| a * b)?,
            Op::AvgPool { kernel, stride } => avg_pool(graph, x, *kernel, *stride)?,
            Op::GlobalAvgPool => {
                let [n, c, h, w] = dims4(graph, x, &node.name)?;
                avg_pool_global(x, n, c, h * w, |v| v)
            }
            Op::Upsample2x => upsample2x(graph, x)?,
            Op::Flatten => {
                let n = x.shape.first().copied().unwrap_or(1);
                let f = x.len().checked_div(n).unwrap_or(0);
                Tensor::new(vec![n, f], x.data.clone())?
            }
            Op::Gemm { weight, bias } => {
                let (wt, bt) = (p(weight)?, p(bias)?);
                let (out_f, in_f) = (wt.shape[0], wt.shape[1]);
                let n = x.shape.first().copied().unwrap_or(0);
                if x.shape.len() != 2 || x.shape[1] != in_f {
                    return Err(err(
                        graph,
                        format!("gemm {}: input {:?}", node.name, x.shape),
                    ));
                }
                let mut o = vec![0.0f32; n * out_f];
                for ni in 0..n {
                    for oi in 0..out_f {
                        let mut acc = f64::from(bt.data[oi]);
                        for ii in 0..in_f {
                            acc += f64::from(x.data[ni * in_f + ii])
                                * f64::from(wt.data[oi * in_f + ii]);
                        }
                        o[ni * out_f + oi] = acc as f32;
                    }
                }
                Tensor::new(vec![n, out_f], o)?
            }
            Op::L2Normalize { eps } => {
                let n = x.shape.first().copied().unwrap_or(0);
                let c = x.shape.get(1).copied().unwrap_or(1);
                let inner: usize = x.shape.iter().skip(2).product();
                let mut o = x.clone();
                for ni in 0..n {
                    for s in 0..inner {
                        let idx = |ci: usize| (ni * c + ci) * inner + s;
                        let norm = (0..c)
                            .map(|ci| f64::from(x.data[idx(ci)]).powi(2))
                            .sum::<f64>()
                            .sqrt()
                            .max(f64::from(*eps));
                        for ci in 0..c {
                            o.data[idx(ci)] = (f64::from(x.data[idx(ci)]) / norm) as f32;
                        }
                    }
                }
                o
            }
            Op::Gem { p: pw, eps } => {
                let [n, c, h, w] = dims4(graph, x, &node.name)?;
                let (pw, eps) = (f64::from(*pw), f64::from(*eps));
                let pooled = avg_pool_global(x, n, c, h * w, |v| v.max(eps).powf(pw));
                map(&pooled, |v| v.powf(1.0 / pw))
            }
            Op::Concat { axis } => concat(graph, &args, *axis)?,
        };
        values.insert(&node.output, out);
    }
    graph
        .outputs
        .iter()
        .map(|o| {
            values
                .get(o.as_str())
                .cloned()
                .ok_or_else(|| err(graph, format!("output {o} missing")))
        })
        .collect()
}

fn map(x: &Tensor, f: impl Fn(f64) -> f64) -> Tensor {
    Tensor {
        shape: x.shape.clone(),
        data: x.data.iter().map(|&v| f(f64::from(v)) as f32).collect(),
    }
}

fn conv(
    g: &Graph,
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    stride: usize,
    pad: usize,
    groups: usize,
) -> Result<Tensor> {
    let [n, c, h, wd] = dims4(g, x, "conv input")?;
    let [oc, icg, k, _] = dims4(g, w, "conv weight")?;
    if icg * groups != c || stride == 0 || h + 2 * pad < k || wd + 2 * pad < k {
        return Err(err(
            g,
            format!("conv: input {:?} vs weight {:?}", x.shape, w.shape),
        ));
    }
    let oh = (h + 2 * pad - k) / stride + 1;
    let ow = (wd + 2 * pad - k) / stride + 1;
    let ocg = oc / groups;
    let mut o = vec![0.0f32; n * oc * oh * ow];
    for ni in 0..n {
        for oci in 0..oc {
            let gi = oci / ocg;
            for oy in 0..oh {
                for ox in 0..ow {
                    let mut acc = b.map_or(0.0, |b| f64::from(b.data[oci]));
                    for ici in 0..icg {
                        let ci = gi * icg + ici;
                        for ky in 0..k {
                            let iy = (oy * stride + ky) as isize - pad as isize;
                            if iy < 0 || iy >= h as isize {
                                continue;
                            }
                            for kx in 0..k {
                                let ix = (ox * stride + kx) as isize - pad as isize;
                                if ix < 0 || ix >= wd as isize {
                                    continue;
                                }
                                let xv =
                                    x.data[((ni * c + ci) * h + iy as usize) * wd + ix as usize];
                                let wv = w.data[((oci * icg + ici) * k + ky) * k + kx];
                                acc += f64::from(xv) * f64::from(wv);
                            }
                        }
                    }
                    o[((ni * oc + oci) * oh + oy) * ow + ox] = acc as f32;
                }
            }
        }
    }
    Tensor::new(vec![n, oc, oh, ow], o)
}

/// Numpy broadcasting for tensors of equal rank.
fn broadcast(g: &Graph, a: &Tensor, b: &Tensor, f: impl Fn(f64, f64) -> f64) -> Result<Tensor> {
    if a.shape.len() != b.shape.len() {
        return Err(err(
            g,
            format!("broadcast {:?} with {:?}", a.shape, b.shape),
        ));
    }
    let mut shape = Vec::with_capacity(a.shape.len());
    for (&x, &y) in a.shape.iter().zip(&b.shape) {
        if x != y && x != 1 && y != 1 {
            return Err(err(
                g,
                format!("broadcast {:?} with {:?}", a.shape, b.shape),
            ));
        }
        shape.push(x.max(y));
    }
    let total: usize = shape.iter().product();
    let strides = |s: &[usize]| {
        let mut st = vec![0usize; s.len()];
        let mut acc = 1;
        for i in (0..s.len()).rev() {
            st[i] = if s[i] == 1 { 0 } else { acc };
            acc *= s[i];
        }
        st
    };
    let (sa, sb) = (strides(&a.shape), strides(&b.shape));
    let mut data = Vec::with_capacity(total);
    let mut idx = vec![0usize; shape.len()];
    for _ in 0..total {
        let ia: usize = idx.iter().zip(&sa).map(|(i, s)| i * s).sum();
        let ib: usize = idx.iter().zip(&sb).map(|(i, s)| i * s).sum();
        data.push(f(f64::from(a.data[ia]), f64::from(b.data[ib])) as f32);
        for d in (0..shape.len()).rev() {
            idx[d] += 1;
            if idx[d] < shape[d] {
                break;
            }
            idx[d] = 0;
        }
    }
    Tensor::new(shape, data)
}

fn avg_pool(g: &Graph, x: &Tensor, k: usize, s: usize) -> Result<Tensor> {
    let [n, c, h, w] = dims4(g, x, "avg pool")?;
    if k == 0 || s == 0 || h < k || w < k {
        return Err(err(g, format!("avg pool {k}/{s} on {:?}", x.shape)));
    }
    let (oh, ow) = ((h - k) / s + 1, (w - k) / s + 1);
    let mut o = vec![0.0f32; n * c * oh * ow];
    for p in 0..n * c {
        for oy in 0..oh {
            for ox in 0..ow {
                let mut acc = 0.0f64;
                for ky in 0..k {
                    for kx in 0..k {
                        acc += f64::from(x.data[(p * h + oy * s + ky) * w + ox * s + kx]);
                    }
                }
                o[(p * oh + oy) * ow + ox] = (acc / (k * k) as f64) as f32;
            }
        }
    }
    Tensor::new(vec![n, c, oh, ow], o)
}

fn avg_pool_global(x: &Tensor, n: usize, c: usize, hw: usize, f: impl Fn(f64) -> f64) -> Tensor {
    let data = (0..n * c)
        .map(|p| {
            let s: f64 = x.data[p * hw..(p + 1) * hw]
                .iter()
                .map(|&v| f(f64::from(v)))
                .sum();
            (s / hw.max(1) as f64) as f32
        })
        .collect();
    Tensor {
        shape: vec![n, c, 1, 1],
        data,
    }
}

/// Half-pixel bilinear 2x, edge-clamped.
fn upsample2x(g: &Graph, x: &Tensor) -> Result<Tensor> {
    let [n, c, h, w] = dims4(g, x, "upsample")?;
    let (oh, ow) = (2 * h, 2 * w);
    let src = |o: usize, len: usize| {
        let s = ((o as f64 + 0.5) / 2.0 - 0.5).max(0.0);
        let i0 = (s.floor() as usize).min(len - 1);
        let i1 = (i0 + 1).min(len - 1);
        (i0, i1, s - i0 as f64)
    };
    let mut o = vec![0.0f32; n * c * oh * ow];
    for p in 0..n * c {
        for oy in 0..oh {
            let (y0, y1, fy) = src(oy, h);
            for ox in 0..ow {
                let (x0, x1, fx) = src(ox, w);
                let at = |y: usize, xx: usize| f64::from(x.data[(p * h + y) * w + xx]);
                let top = at(y0, x0) * (1.0 - fx) + at(y0, x1) * fx;
                let bot = at(y1, x0) * (1.0 - fx) + at(y1, x1) * fx;
                o[(p * oh + oy) * ow + ox] = (top * (1.0 - fy) + bot * fy) as f32;
            }
        }
    }
    Tensor::new(vec![n, c, oh, ow], o)
}

fn concat(g: &Graph, xs: &[&Tensor], axis: usize) -> Result<Tensor> {
    let first = xs[0];
    let rank = first.shape.len();
    if axis >= rank {
        return Err(err(g, format!("concat axis {axis} of rank {rank}")));
    }
    let outer: usize = first.shape[..axis].iter().product();
    let inner: usize = first.shape[axis + 1..].iter().product();
    let mut shape = first.shape.clone();
    shape[axis] = 0;
    for t in xs {
        let same = t.shape.len() == rank
            && t.shape[..axis] == first.shape[..axis]
            && t.shape[axis + 1..] == first.shape[axis + 1..];
        if !same {
            return Err(err(
                g,
                format!("concat {:?} with {:?}", first.shape, t.shape),
            ));
        }
        shape[axis] += t.shape[axis];
    }
    let mut data = Vec::with_capacity(shape.iter().product());
    for o in 0..outer {
        for t in xs {
            let len = t.shape[axis] * inner;
            data.extend_from_slice(&t.data[o * len..(o + 1) * len]);
        }
    }
    Tensor::new(shape, data)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contract::{CONTRACT_VERSION, ModelContract};
    use crate::graph::GraphBuilder;

    fn contract() -> ModelContract {
        ModelContract {
            version: CONTRACT_VERSION,
            task: "test".into(),
            architecture: "test".into(),
            inputs: Vec::new(),
            outputs: Vec::new(),
            extra: serde_json::Value::Null,
        }
    }

    #[test]
    fn conv_of_identity_kernel_is_identity_and_upsample_keeps_constants() {
        let mut b = GraphBuilder::new("t", 3, contract());
        let x = b.input("x", 2);
        let c = b.conv("c", &x, 2, 3, 1, 1, false);
        let u = b.upsample2x("u", &c);
        b.output(&c);
        b.output(&u);
        let w = b.param_mut("c.weight").unwrap();
        w.data.iter_mut().for_each(|v| *v = 0.0);
        w.data[4] = 1.0; // out 0 <- in 0 centre
        w.data[3 * 9 + 4] = 1.0; // out 1 <- in 1 centre ([1, 1, 1, 1])
        let g = b.finish().unwrap();
        let input = Tensor::new(vec![1, 2, 3, 4], (0..24).map(|v| v as f32).collect()).unwrap();
        let out = run(&g, std::slice::from_ref(&input)).unwrap();
        assert_eq!(out[0], input);
        assert_eq!(out[1].shape, vec![1, 2, 6, 8]);
        // Corners are clamped copies; the value between samples 0 and 1 at 0.25 / 0.75.
        assert_eq!(out[1].data[0], 0.0);
        assert!((out[1].data[1] - 0.25).abs() < 1e-6);
        assert!((out[1].data[2] - 0.75).abs() < 1e-6);
        assert_eq!(out[1].data[7], 3.0);
    }

    #[test]
    fn broadcasting_mul_by_spatial_map() {
        let mut b = GraphBuilder::new("t", 3, contract());
        let x = b.input("x", 2);
        let m = b.input("m", 1);
        let y = b.mul("y", &x, &m);
        b.output(&y);
        let g = b.finish().unwrap();
        let xs = Tensor::new(vec![1, 2, 1, 2], vec![1.0, 2.0, 3.0, 4.0]).unwrap();
        let ms = Tensor::new(vec![1, 1, 1, 2], vec![10.0, 100.0]).unwrap();
        let out = run(&g, &[xs, ms]).unwrap();
        assert_eq!(out[0].data, vec![10.0, 200.0, 30.0, 400.0]);
    }
}

//! The layer graph: one description of a network that is trained with
//! candle ([`crate::train`]), exported to ONNX ([`crate::onnx`]) and run by
//! tract or ONNX Runtime ([`crate::infer`]).
//!
//! A [`Graph`] is a list of [`Node`]s in topological order; each node reads
//! named values and writes one named value. Parameters (weights, biases,
//! batch-norm statistics) live in [`Graph::params`] by name. Tensors are NCHW
//! f32. Every op's semantics is stated on its variant, and the ONNX export,
//! the candle interpreter and the reference tests follow exactly that text.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use crate::contract::ModelContract;
use crate::rng::SplitMix64;
use crate::tensor::Tensor;
use crate::{Error, Result};

/// Default batch-norm epsilon (as PyTorch).
pub const BN_EPS: f32 = 1e-5;
/// Default batch-norm running-statistics momentum (as PyTorch: new = (1-m) old + m batch).
pub const BN_MOMENTUM: f32 = 0.1;
/// Default epsilon of L2 normalisation (`x / max(|x|, eps)`).
pub const L2_EPS: f32 = 1e-12;
/// Default GeM clamp (`x` is clamped to at least this before the power).
pub const GEM_EPS: f32 = 1e-6;

/// One operation. Shapes are NCHW unless stated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Op {
    /// 2-D convolution, weight `[out, in/groups, k, k]`, optional bias
    /// `[out]`, symmetric zero padding, square stride. ONNX `Conv`.
    Conv {
        /// Parameter name of the weight.
        weight: String,
        /// Parameter name of the bias.
        bias: Option<String>,
        /// Stride (both axes).
        stride: usize,
        /// Zero padding on every side.
        padding: usize,
        /// Channel groups.
        groups: usize,
    },
    /// Batch normalisation over channels: `y = (x - mean) / sqrt(var + eps)
    /// * scale + bias`. In training, batch statistics are used (biased
    /// variance) and the running ones updated with `momentum` (unbiased
    /// variance, as PyTorch). ONNX `BatchNormalization` (inference form).
    BatchNorm {
        /// Parameter name of gamma `[C]`.
        scale: String,
        /// Parameter name of beta `[C]`.
        bias: String,
        /// Buffer name of the running mean `[C]`.
        mean: String,
        /// Buffer name of the running variance `[C]`.
        var: String,
        /// Epsilon.
        eps: f32,
        /// Running-statistics momentum.
        momentum: f32,
    },
    /// `max(x, 0)`. ONNX `Relu`.
    Relu,
    /// `1 / (1 + exp(-x))`. ONNX `Sigmoid`.
    Sigmoid,
    /// `min(max(x, min), max)`. ONNX `Clip`.
    Clip {
        /// Lower bound.
        min: f32,
        /// Upper bound.
        max: f32,
    },
    /// Element-wise sum of two inputs, numpy broadcasting. ONNX `Add`.
    Add,
    /// Element-wise product of two inputs, numpy broadcasting (e.g. an
    /// `[N,1,H,W]` spatial map or an `[N,C,1,1]` channel gate times
    /// `[N,C,H,W]`). ONNX `Mul`.
    Mul,
    /// Average pooling, square kernel and stride, no padding (floor).
    /// ONNX `AveragePool`.
    AvgPool {
        /// Kernel size.
        kernel: usize,
        /// Stride.
        stride: usize,
    },
    /// Mean over H and W, output `[N,C,1,1]`. ONNX `GlobalAveragePool`.
    GlobalAvgPool,
    /// Bilinear 2x upsampling, half-pixel centres, edge-clamped (PyTorch
    /// `align_corners=False`). ONNX `Resize` (linear, half_pixel, scales 2).
    Upsample2x,
    /// `[N, ...]` to `[N, prod(...)]`. ONNX `Flatten` (axis 1).
    Flatten,
    /// Fully connected on `[N, in]`: `y = x W^T + b`, weight `[out, in]`,
    /// bias `[out]`. ONNX `Gemm` (transB = 1).
    Gemm {
        /// Parameter name of the weight.
        weight: String,
        /// Parameter name of the bias.
        bias: String,
    },
    /// `x / max(||x||_2, eps)` along axis 1. ONNX `ReduceL2` + `Max` + `Div`.
    L2Normalize {
        /// Epsilon.
        eps: f32,
    },
    /// Generalised-mean pooling: `(mean_hw(max(x, eps)^p))^(1/p)`, output
    /// `[N,C,1,1]`, fixed `p`. ONNX `Clip` + `Pow` + `GlobalAveragePool` + `Pow`.
    Gem {
        /// The power.
        p: f32,
        /// Clamp before the power.
        eps: f32,
    },
    /// Concatenation of all inputs along `axis`. ONNX `Concat`.
    Concat {
        /// The axis.
        axis: usize,
    },
}

impl Op {
    /// Parameter and buffer names this op reads.
    pub fn param_names(&self) -> Vec<&str> {
        match self {
            Op::Conv { weight, bias, .. } => {
                let mut v = vec![weight.as_str()];
                if let Some(b) = bias {
                    v.push(b.as_str());
                }
                v
            }
            Op::BatchNorm {
                scale,
                bias,
                mean,
                var,
                ..
            } => vec![scale, bias, mean, var],
            Op::Gemm { weight, bias } => vec![weight, bias],
            _ => Vec::new(),
        }
    }
}

/// One node: `output = op(inputs...)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Node {
    /// Unique node name.
    pub name: String,
    /// The operation.
    pub op: Op,
    /// Input value names.
    pub inputs: Vec<String>,
    /// Output value name.
    pub output: String,
}

/// A network: inputs, nodes in topological order, outputs, parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Graph {
    /// Graph name (the ONNX graph name).
    pub name: String,
    /// Input value names with their channel counts.
    pub inputs: Vec<(String, usize)>,
    /// Output value names.
    pub outputs: Vec<String>,
    /// Nodes in topological order.
    pub nodes: Vec<Node>,
    /// Trainable parameters and buffers by name.
    pub params: BTreeMap<String, Tensor>,
    /// Names in `params` that are buffers (batch-norm running statistics),
    /// updated by training but not by the optimiser.
    pub buffers: BTreeSet<String>,
    /// The I/O contract written into the ONNX metadata.
    pub contract: ModelContract,
}

impl Graph {
    /// Number of trainable values (buffers excluded).
    pub fn param_count(&self) -> usize {
        self.params
            .iter()
            .filter(|(k, _)| !self.buffers.contains(*k))
            .map(|(_, t)| t.len())
            .sum()
    }

    fn err(&self, reason: String) -> Error {
        Error::Graph {
            graph: self.name.clone(),
            reason,
        }
    }

    /// Checks topological order, unique outputs, arity, and that every
    /// parameter exists with a consistent shape.
    pub fn validate(&self) -> Result<()> {
        let mut known: BTreeSet<&str> = self.inputs.iter().map(|(n, _)| n.as_str()).collect();
        let mut names = BTreeSet::new();
        for node in &self.nodes {
            if !names.insert(node.name.as_str()) {
                return Err(self.err(format!("duplicate node name {}", node.name)));
            }
            for i in &node.inputs {
                if !known.contains(i.as_str()) {
                    return Err(self.err(format!(
                        "node {} reads {i}, which is not computed before it",
                        node.name
                    )));
                }
            }
            let arity_ok = match node.op {
                Op::Add | Op::Mul => node.inputs.len() == 2,
                Op::Concat { .. } => !node.inputs.is_empty(),
                _ => node.inputs.len() == 1,
            };
            if !arity_ok {
                return Err(self.err(format!(
                    "node {} has {} inputs",
                    node.name,
                    node.inputs.len()
                )));
            }
            for p in node.op.param_names() {
                if !self.params.contains_key(p) {
                    return Err(self.err(format!("node {} needs parameter {p}", node.name)));
                }
            }
            self.check_param_shapes(node)?;
            if !known.insert(node.output.as_str()) {
                return Err(self.err(format!("value {} is written twice", node.output)));
            }
        }
        for o in &self.outputs {
            if !known.contains(o.as_str()) {
                return Err(self.err(format!("output {o} is never computed")));
            }
        }
        Ok(())
    }

    /// The sub-graph that computes `outputs` (value names of this graph):
    /// only the nodes they depend on, and only the parameters and buffers
    /// those nodes read. Inputs, name and contract are kept. Errors when an
    /// output is not a value of the graph.
    pub fn pruned(&self, outputs: &[&str]) -> Result<Graph> {
        let mut needed: BTreeSet<&str> = outputs.iter().copied().collect();
        let mut keep = vec![false; self.nodes.len()];
        for (i, node) in self.nodes.iter().enumerate().rev() {
            if needed.contains(node.output.as_str()) {
                keep[i] = true;
                needed.extend(node.inputs.iter().map(String::as_str));
            }
        }
        let computed: BTreeSet<&str> = self
            .nodes
            .iter()
            .map(|n| n.output.as_str())
            .chain(self.inputs.iter().map(|(n, _)| n.as_str()))
            .collect();
        if let Some(o) = outputs.iter().find(|o| !computed.contains(**o)) {
            return Err(self.err(format!("cannot prune to {o}: not a value of the graph")));
        }
        let nodes: Vec<Node> = self
            .nodes
            .iter()
            .zip(&keep)
            .filter(|(_, k)| **k)
            .map(|(n, _)| n.clone())
            .collect();
        let used: BTreeSet<&str> = nodes.iter().flat_map(|n| n.op.param_names()).collect();
        let g = Graph {
            name: self.name.clone(),
            inputs: self.inputs.clone(),
            outputs: outputs.iter().map(|o| (*o).to_owned()).collect(),
            params: self
                .params
                .iter()
                .filter(|(k, _)| used.contains(k.as_str()))
                .map(|(k, v)| (k.clone(), v.clone()))
                .collect(),
            buffers: self
                .buffers
                .iter()
                .filter(|k| used.contains(k.as_str()))
                .cloned()
                .collect(),
            nodes,
            contract: self.contract.clone(),
        };
        g.validate()?;
        Ok(g)
    }

    /// `second` fed by `self`: every input of `second` must be a value
    /// computed by `self` (same name and channel count is the caller's
    /// contract). The result has `self`'s inputs, `second`'s outputs, both
    /// node lists and both parameter sets (a name in both is an error), and
    /// the given name and contract.
    pub fn chain(&self, second: &Graph, name: &str, contract: ModelContract) -> Result<Graph> {
        let produced: BTreeSet<&str> = self
            .nodes
            .iter()
            .map(|n| n.output.as_str())
            .chain(self.inputs.iter().map(|(n, _)| n.as_str()))
            .collect();
        if let Some((i, _)) = second
            .inputs
            .iter()
            .find(|(i, _)| !produced.contains(i.as_str()))
        {
            return Err(self.err(format!(
                "cannot chain {}: its input {i} is not a value of {}",
                second.name, self.name
            )));
        }
        if let Some(k) = second.params.keys().find(|k| self.params.contains_key(*k)) {
            return Err(self.err(format!(
                "cannot chain {}: parameter {k} is in both graphs",
                second.name
            )));
        }
        let mut params = self.params.clone();
        params.extend(second.params.iter().map(|(k, v)| (k.clone(), v.clone())));
        let mut buffers = self.buffers.clone();
        buffers.extend(second.buffers.iter().cloned());
        let g = Graph {
            name: name.to_owned(),
            inputs: self.inputs.clone(),
            outputs: second.outputs.clone(),
            nodes: self.nodes.iter().chain(&second.nodes).cloned().collect(),
            params,
            buffers,
            contract,
        };
        g.validate()?;
        Ok(g)
    }

    fn check_param_shapes(&self, node: &Node) -> Result<()> {
        let shape = |n: &str| {
            self.params
                .get(n)
                .map(|t| t.shape.clone())
                .unwrap_or_default()
        };
        match &node.op {
            Op::Conv {
                weight,
                bias,
                groups,
                ..
            } => {
                let w = shape(weight);
                if w.len() != 4 || w[2] != w[3] || *groups == 0 || w[0] % groups != 0 {
                    return Err(self.err(format!("conv {}: weight shape {w:?}", node.name)));
                }
                if let Some(b) = bias
                    && shape(b) != vec![w[0]]
                {
                    return Err(self.err(format!("conv {}: bias shape", node.name)));
                }
            }
            Op::BatchNorm {
                scale,
                bias,
                mean,
                var,
                ..
            } => {
                let c = shape(scale);
                if c.len() != 1 || shape(bias) != c || shape(mean) != c || shape(var) != c {
                    return Err(self.err(format!("batch norm {}: shapes differ", node.name)));
                }
            }
            Op::Gemm { weight, bias } => {
                let w = shape(weight);
                if w.len() != 2 || shape(bias) != vec![w[0]] {
                    return Err(self.err(format!("gemm {}: weight {w:?}", node.name)));
                }
            }
            _ => {}
        }
        Ok(())
    }
}

/// A value being built: its name and channel count (features for `[N, F]`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Value {
    /// Value name.
    pub name: String,
    /// Channels (axis 1).
    pub channels: usize,
}

/// Builds a [`Graph`] with seeded initial parameters (He-normal convs,
/// `1/sqrt(fan_in)` normal Gemm, zero biases, identity batch norm).
#[derive(Debug)]
pub struct GraphBuilder {
    graph: Graph,
    rng: SplitMix64,
}

impl GraphBuilder {
    /// A new builder; `seed` fixes every initial parameter.
    pub fn new(name: &str, seed: u64, contract: ModelContract) -> Self {
        Self {
            graph: Graph {
                name: name.to_owned(),
                inputs: Vec::new(),
                outputs: Vec::new(),
                nodes: Vec::new(),
                params: BTreeMap::new(),
                buffers: BTreeSet::new(),
                contract,
            },
            rng: SplitMix64::new(seed),
        }
    }

    /// Declares a graph input.
    pub fn input(&mut self, name: &str, channels: usize) -> Value {
        self.graph.inputs.push((name.to_owned(), channels));
        Value {
            name: name.to_owned(),
            channels,
        }
    }

    /// Marks a value as a graph output.
    pub fn output(&mut self, v: &Value) {
        self.graph.outputs.push(v.name.clone());
    }

    fn push(&mut self, name: &str, op: Op, inputs: &[&Value], channels: usize) -> Value {
        self.graph.nodes.push(Node {
            name: name.to_owned(),
            op,
            inputs: inputs.iter().map(|v| v.name.clone()).collect(),
            output: name.to_owned(),
        });
        Value {
            name: name.to_owned(),
            channels,
        }
    }

    fn normal(&mut self, shape: Vec<usize>, std: f64) -> Tensor {
        let n: usize = shape.iter().product();
        let data = (0..n).map(|_| (self.rng.normal() * std) as f32).collect();
        Tensor { shape, data }
    }

    fn param(&mut self, name: String, t: Tensor) -> String {
        self.graph.params.insert(name.clone(), t);
        name
    }

    /// Convolution with `padding = kernel / 2` ("same" for odd kernels at stride 1).
    // The arguments mirror a conv layer's hyper-parameters one to one.
    #[allow(clippy::too_many_arguments)]
    pub fn conv(
        &mut self,
        name: &str,
        x: &Value,
        out: usize,
        kernel: usize,
        stride: usize,
        groups: usize,
        bias: bool,
    ) -> Value {
        let fan_in = (x.channels / groups.max(1)) * kernel * kernel;
        let w = self.normal(
            vec![out, x.channels / groups.max(1), kernel, kernel],
            (2.0 / fan_in.max(1) as f64).sqrt(),
        );
        let weight = self.param(format!("{name}.weight"), w);
        let bias = bias.then(|| self.param(format!("{name}.bias"), Tensor::zeros(vec![out])));
        self.push(
            name,
            Op::Conv {
                weight,
                bias,
                stride,
                padding: kernel / 2,
                groups,
            },
            &[x],
            out,
        )
    }

    /// Batch normalisation with identity initial parameters.
    pub fn batch_norm(&mut self, name: &str, x: &Value) -> Value {
        let c = x.channels;
        let ones = || Tensor {
            shape: vec![c],
            data: vec![1.0; c],
        };
        let scale = self.param(format!("{name}.weight"), ones());
        let bias = self.param(format!("{name}.bias"), Tensor::zeros(vec![c]));
        let mean = self.param(format!("{name}.running_mean"), Tensor::zeros(vec![c]));
        let var = self.param(format!("{name}.running_var"), ones());
        self.graph.buffers.insert(mean.clone());
        self.graph.buffers.insert(var.clone());
        self.push(
            name,
            Op::BatchNorm {
                scale,
                bias,
                mean,
                var,
                eps: BN_EPS,
                momentum: BN_MOMENTUM,
            },
            &[x],
            c,
        )
    }

    /// ReLU.
    pub fn relu(&mut self, name: &str, x: &Value) -> Value {
        self.push(name, Op::Relu, &[x], x.channels)
    }

    /// Sigmoid.
    pub fn sigmoid(&mut self, name: &str, x: &Value) -> Value {
        self.push(name, Op::Sigmoid, &[x], x.channels)
    }

    /// Clip to `[min, max]`.
    pub fn clip(&mut self, name: &str, x: &Value, min: f32, max: f32) -> Value {
        self.push(name, Op::Clip { min, max }, &[x], x.channels)
    }

    /// `a + b` (broadcasting); the result has the larger channel count.
    pub fn add(&mut self, name: &str, a: &Value, b: &Value) -> Value {
        self.push(name, Op::Add, &[a, b], a.channels.max(b.channels))
    }

    /// `a * b` (broadcasting); the result has the larger channel count.
    pub fn mul(&mut self, name: &str, a: &Value, b: &Value) -> Value {
        self.push(name, Op::Mul, &[a, b], a.channels.max(b.channels))
    }

    /// Average pooling.
    pub fn avg_pool(&mut self, name: &str, x: &Value, kernel: usize, stride: usize) -> Value {
        self.push(name, Op::AvgPool { kernel, stride }, &[x], x.channels)
    }

    /// Global average pooling to `[N,C,1,1]`.
    pub fn global_avg_pool(&mut self, name: &str, x: &Value) -> Value {
        self.push(name, Op::GlobalAvgPool, &[x], x.channels)
    }

    /// Bilinear 2x upsampling.
    pub fn upsample2x(&mut self, name: &str, x: &Value) -> Value {
        self.push(name, Op::Upsample2x, &[x], x.channels)
    }

    /// Flatten `[N,C,1,1]` (or any `[N, ...]`) to `[N, features]`; the caller
    /// gives the feature count.
    pub fn flatten(&mut self, name: &str, x: &Value, features: usize) -> Value {
        self.push(name, Op::Flatten, &[x], features)
    }

    /// Fully connected layer `[N, in] -> [N, out]`.
    pub fn gemm(&mut self, name: &str, x: &Value, out: usize) -> Value {
        let w = self.normal(
            vec![out, x.channels],
            (1.0 / x.channels.max(1) as f64).sqrt(),
        );
        let weight = self.param(format!("{name}.weight"), w);
        let bias = self.param(format!("{name}.bias"), Tensor::zeros(vec![out]));
        self.push(name, Op::Gemm { weight, bias }, &[x], out)
    }

    /// L2 normalisation along axis 1.
    pub fn l2_normalize(&mut self, name: &str, x: &Value) -> Value {
        self.push(name, Op::L2Normalize { eps: L2_EPS }, &[x], x.channels)
    }

    /// GeM pooling with power `p`.
    pub fn gem(&mut self, name: &str, x: &Value, p: f32) -> Value {
        self.push(name, Op::Gem { p, eps: GEM_EPS }, &[x], x.channels)
    }

    /// Concatenation along channels.
    pub fn concat(&mut self, name: &str, xs: &[&Value]) -> Value {
        let c = xs.iter().map(|v| v.channels).sum();
        self.push(name, Op::Concat { axis: 1 }, xs, c)
    }

    /// Direct access to a parameter (to set a non-default initial value).
    pub fn param_mut(&mut self, name: &str) -> Option<&mut Tensor> {
        self.graph.params.get_mut(name)
    }

    /// The finished graph, validated.
    pub fn finish(self) -> Result<Graph> {
        self.graph.validate()?;
        Ok(self.graph)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contract::CONTRACT_VERSION;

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
    fn builder_counts_parameters_and_validates() {
        let mut b = GraphBuilder::new("t", 1, contract());
        let x = b.input("x", 3);
        let c = b.conv("c", &x, 8, 3, 1, 1, true);
        let n = b.batch_norm("bn", &c);
        let r = b.relu("r", &n);
        b.output(&r);
        let g = b.finish().unwrap();
        assert_eq!(g.param_count(), 8 * 3 * 9 + 8 + 8 + 8);
        assert_eq!(g.buffers.len(), 2);
    }

    #[test]
    fn pruned_keeps_only_what_an_output_needs_and_chain_rejoins() {
        let mut b = GraphBuilder::new("t", 1, contract());
        let x = b.input("x", 3);
        let c = b.conv("c", &x, 4, 3, 1, 1, true);
        let r = b.relu("r", &c);
        let h = b.conv("h", &r, 2, 1, 1, 1, true);
        b.output(&h);
        let g = b.finish().unwrap();
        let p = g.pruned(&["r"]).unwrap();
        assert_eq!(p.nodes.len(), 2);
        assert_eq!(p.outputs, vec!["r".to_owned()]);
        assert!(
            p.params.keys().all(|k| k.starts_with("c.")),
            "{:?}",
            p.params.keys()
        );
        assert!(g.pruned(&["nope"]).is_err());

        let mut hb = GraphBuilder::new("head", 2, contract());
        let ri = hb.input("r", 4);
        let o = hb.conv("o", &ri, 1, 1, 1, 1, true);
        hb.output(&o);
        let head = hb.finish().unwrap();
        let joined = p.chain(&head, "joined", contract()).unwrap();
        assert_eq!(joined.inputs, vec![("x".to_owned(), 3)]);
        assert_eq!(joined.outputs, vec!["o".to_owned()]);
        assert_eq!(joined.nodes.len(), 3);
        // A head reading a value the first graph lacks is refused.
        assert!(head.chain(&head, "bad", contract()).is_err());
    }

    #[test]
    fn validate_rejects_unknown_input() {
        let mut b = GraphBuilder::new("t", 1, contract());
        let x = b.input("x", 3);
        let ghost = Value {
            name: "ghost".into(),
            channels: 3,
        };
        let s = b.add("s", &x, &ghost);
        b.output(&s);
        assert!(b.finish().is_err());
    }
}

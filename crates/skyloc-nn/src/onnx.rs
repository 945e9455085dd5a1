//! Export of a [`Graph`] to ONNX (opset [`OPSET`]), with the model's I/O
//! [`ModelContract`] stored as JSON in the metadata under
//! [`CONTRACT_KEY`].
//!
//! Every [`Op`] maps to the ONNX operators its doc names; parameters become
//! initializers (only the ones a node reads, in name order). Image inputs
//! are float tensors `[N, C, H, W]` with `dim_param` "N", "H", "W" and the
//! channel count fixed, unless the contract gives the input another shape.
//! Outputs carry no shape. The bytes are a pure function of the graph: the
//! same graph always gives the same file.

use std::path::{Path, PathBuf};

use prost::Message;
use tract_onnx::pb::{
    self, AttributeProto, GraphProto, ModelProto, NodeProto, OperatorSetIdProto,
    StringStringEntryProto, TensorProto, TensorShapeProto, TypeProto, ValueInfoProto,
    attribute_proto::AttributeType, tensor_proto::DataType, tensor_shape_proto::Dimension,
    tensor_shape_proto::dimension, type_proto,
};

use crate::contract::{CONTRACT_KEY, Dim, ModelContract};
use crate::graph::{Graph, Node, Op};
use crate::{Error, Result};

/// The ONNX operator set the export targets.
pub const OPSET: i64 = 17;
/// The ONNX IR version written into the model.
pub const IR_VERSION: i64 = 8;
/// `producer_name` of every exported model.
pub const PRODUCER: &str = "skyloc";
/// Symbolic names of the batch, height and width axes of image inputs.
const DEFAULT_DIM_PARAMS: [&str; 3] = ["N", "H", "W"];
/// Bilinear upsampling factor of [`Op::Upsample2x`].
const UPSAMPLE_FACTOR: f32 = 2.0;

/// The ONNX model bytes of `graph` (validated first).
pub fn to_onnx_bytes(graph: &Graph) -> Result<Vec<u8>> {
    Ok(to_model_proto(graph)?.encode_to_vec())
}

/// Writes `graph` as an ONNX file at `path` (temp file + rename).
pub fn write_onnx(graph: &Graph, path: &Path) -> Result<()> {
    let bytes = to_onnx_bytes(graph)?;
    write_atomic(path, &bytes)
}

/// The bytes of the model file at `path`, refusing what is not a regular
/// file (a FIFO would block, a device never end) before opening it.
pub fn read_model_file(path: &Path) -> Result<Vec<u8>> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        return Err(Error::io(
            path,
            std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "not a regular file (a model must be an ONNX file)",
            ),
        ));
    }
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

/// Reads the [`ModelContract`] from the metadata of the ONNX file at `path`.
pub fn read_contract(path: &Path) -> Result<ModelContract> {
    let bytes = read_model_file(path)?;
    let proto = decode_model(&bytes, path)?;
    contract_of(&proto, path)
}

/// The float initializers of ONNX `bytes` (as [`write_onnx`] writes them:
/// little-endian `raw_data`, or `float_data`) by name; `path` names the
/// source in errors. With [`Graph`] skeletons built from the same
/// hyper-parameters this recovers a shipped model's parameters.
pub fn read_initializers(
    bytes: &[u8],
    path: &Path,
) -> Result<std::collections::BTreeMap<String, crate::Tensor>> {
    let proto = decode_model(bytes, path)?;
    let model_err = |reason: String| Error::Model {
        path: path.to_path_buf(),
        reason,
    };
    let mut out = std::collections::BTreeMap::new();
    let graph = proto
        .graph
        .as_ref()
        .ok_or_else(|| model_err("no graph".into()))?;
    for t in &graph.initializer {
        if t.data_type != DataType::Float as i32 {
            continue;
        }
        let shape: Vec<usize> = t
            .dims
            .iter()
            .map(|&d| usize::try_from(d))
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| model_err(format!("initializer {}: negative dimension", t.name)))?;
        let data: Vec<f32> = if !t.raw_data.is_empty() {
            if t.raw_data.len() % 4 != 0 {
                return Err(model_err(format!(
                    "initializer {}: raw data of {} bytes is not f32",
                    t.name,
                    t.raw_data.len()
                )));
            }
            t.raw_data
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect()
        } else {
            t.float_data.clone()
        };
        let tensor = crate::Tensor::new(shape, data)
            .map_err(|e| model_err(format!("initializer {}: {e}", t.name)))?;
        out.insert(t.name.clone(), tensor);
    }
    Ok(out)
}

/// Decodes ONNX bytes; `path` names the source in errors. Errors unless the
/// bytes are a protobuf `ModelProto` with a graph.
pub(crate) fn decode_model(bytes: &[u8], path: &Path) -> Result<ModelProto> {
    let model_err = |reason: String| Error::Model {
        path: path.to_path_buf(),
        reason,
    };
    let proto = ModelProto::decode(bytes)
        .map_err(|e| model_err(format!("not an ONNX model (protobuf decoding failed: {e})")))?;
    if proto.graph.is_none() {
        return Err(model_err("not an ONNX model (no graph)".into()));
    }
    Ok(proto)
}

/// The contract in the metadata of a decoded model.
pub(crate) fn contract_of(proto: &ModelProto, path: &Path) -> Result<ModelContract> {
    let model_err = |reason: String| Error::Model {
        path: path.to_path_buf(),
        reason,
    };
    let entry = proto
        .metadata_props
        .iter()
        .find(|e| e.key == CONTRACT_KEY)
        .ok_or_else(|| {
            model_err(format!(
                "metadata key {CONTRACT_KEY} is absent (not a skyloc model?)"
            ))
        })?;
    serde_json::from_str(&entry.value).map_err(|e| {
        model_err(format!(
            "metadata key {CONTRACT_KEY} is not a valid contract: {e}"
        ))
    })
}

/// Writes `bytes` to a temporary sibling of `path`, then renames it over `path`.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let file_name = path
        .file_name()
        .ok_or_else(|| Error::Param {
            name: "path",
            reason: format!("{} has no file name", path.display()),
        })?
        .to_string_lossy();
    let tmp: PathBuf = path.with_file_name(format!(".{file_name}.tmp{}", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

/// The full `ModelProto` of `graph`.
fn to_model_proto(graph: &Graph) -> Result<ModelProto> {
    graph.validate()?;
    let mut ex = Exporter {
        graph,
        nodes: Vec::new(),
        constants: Vec::new(),
    };
    for node in &graph.nodes {
        ex.node(node)?;
    }
    let mut initializer: Vec<TensorProto> = Vec::new();
    let used: std::collections::BTreeSet<&str> = graph
        .nodes
        .iter()
        .flat_map(|n| n.op.param_names())
        .collect();
    for (name, t) in &graph.params {
        if used.contains(name.as_str()) {
            initializer.push(f32_tensor(name, &t.shape, &t.data));
        }
    }
    initializer.append(&mut ex.constants);
    let input = graph
        .inputs
        .iter()
        .map(|(name, c)| input_value_info(graph, name, *c))
        .collect();
    let output = graph
        .outputs
        .iter()
        .map(|name| ValueInfoProto {
            name: name.clone(),
            r#type: Some(float_type(None)),
            doc_string: String::new(),
        })
        .collect();
    let contract = serde_json::to_string(&graph.contract).map_err(|e| Error::Graph {
        graph: graph.name.clone(),
        reason: format!("contract does not serialise: {e}"),
    })?;
    Ok(ModelProto {
        ir_version: IR_VERSION,
        opset_import: vec![OperatorSetIdProto {
            domain: String::new(),
            version: OPSET,
        }],
        producer_name: PRODUCER.into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        graph: Some(GraphProto {
            node: ex.nodes,
            name: graph.name.clone(),
            initializer,
            input,
            output,
            ..Default::default()
        }),
        metadata_props: vec![StringStringEntryProto {
            key: CONTRACT_KEY.into(),
            value: contract,
        }],
        ..Default::default()
    })
}

/// The value info of one graph input: the contract's shape when the
/// contract names the input, else `[N, channels, H, W]`.
fn input_value_info(graph: &Graph, name: &str, channels: usize) -> ValueInfoProto {
    let dims: Vec<Dimension> = match graph.contract.inputs.iter().find(|s| s.name == name) {
        Some(spec) => spec
            .shape
            .iter()
            .map(|d| match d {
                Dim::Fixed(n) => dim_value(*n),
                Dim::Dynamic { name, .. } => dim_param(name),
            })
            .collect(),
        None => vec![
            dim_param(DEFAULT_DIM_PARAMS[0]),
            dim_value(channels),
            dim_param(DEFAULT_DIM_PARAMS[1]),
            dim_param(DEFAULT_DIM_PARAMS[2]),
        ],
    };
    ValueInfoProto {
        name: name.to_owned(),
        r#type: Some(float_type(Some(TensorShapeProto { dim: dims }))),
        doc_string: String::new(),
    }
}

fn dim_value(n: usize) -> Dimension {
    Dimension {
        denotation: String::new(),
        value: Some(dimension::Value::DimValue(n as i64)),
    }
}

fn dim_param(name: &str) -> Dimension {
    Dimension {
        denotation: String::new(),
        value: Some(dimension::Value::DimParam(name.to_owned())),
    }
}

fn float_type(shape: Option<TensorShapeProto>) -> TypeProto {
    TypeProto {
        denotation: String::new(),
        value: Some(type_proto::Value::TensorType(type_proto::Tensor {
            elem_type: DataType::Float as i32,
            shape,
        })),
    }
}

/// A float tensor with little-endian raw data.
fn f32_tensor(name: &str, shape: &[usize], data: &[f32]) -> TensorProto {
    TensorProto {
        dims: shape.iter().map(|&d| d as i64).collect(),
        data_type: DataType::Float as i32,
        name: name.to_owned(),
        raw_data: data.iter().flat_map(|v| v.to_le_bytes()).collect(),
        ..Default::default()
    }
}

fn attr_int(name: &str, i: i64) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: AttributeType::Int as i32,
        i,
        ..Default::default()
    }
}

fn attr_ints(name: &str, ints: Vec<i64>) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: AttributeType::Ints as i32,
        ints,
        ..Default::default()
    }
}

fn attr_float(name: &str, f: f32) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: AttributeType::Float as i32,
        f,
        ..Default::default()
    }
}

fn attr_string(name: &str, s: &str) -> AttributeProto {
    AttributeProto {
        name: name.into(),
        r#type: AttributeType::String as i32,
        s: s.as_bytes().to_vec(),
        ..Default::default()
    }
}

/// Collects the ONNX nodes and the constant initializers of one graph.
struct Exporter<'g> {
    graph: &'g Graph,
    nodes: Vec<NodeProto>,
    constants: Vec<TensorProto>,
}

impl Exporter<'_> {
    /// Adds a scalar (rank 0) float constant named `{node}/{what}`; returns its name.
    fn scalar(&mut self, node: &str, what: &str, v: f32) -> String {
        self.constant(node, what, &[], &[v])
    }

    /// Adds a float constant named `{node}/{what}`; returns its name.
    fn constant(&mut self, node: &str, what: &str, shape: &[usize], data: &[f32]) -> String {
        let name = format!("{node}/{what}");
        self.constants.push(f32_tensor(&name, shape, data));
        name
    }

    fn emit(
        &mut self,
        name: String,
        op_type: &str,
        input: Vec<String>,
        output: String,
        attribute: Vec<AttributeProto>,
    ) {
        self.nodes.push(NodeProto {
            input,
            output: vec![output],
            name,
            op_type: op_type.into(),
            domain: String::new(),
            attribute,
            doc_string: String::new(),
        });
    }

    fn kernel_of(&self, node: &Node, weight: &str) -> Result<i64> {
        self.graph
            .params
            .get(weight)
            .and_then(|t| t.shape.get(2).copied())
            .map(|k| k as i64)
            .ok_or_else(|| Error::Graph {
                graph: self.graph.name.clone(),
                reason: format!("node {}: weight {weight} is not 4-D", node.name),
            })
    }

    fn node(&mut self, node: &Node) -> Result<()> {
        let name = node.name.clone();
        let out = node.output.clone();
        let inputs = node.inputs.clone();
        let x = inputs.first().cloned().unwrap_or_default();
        match &node.op {
            Op::Conv {
                weight,
                bias,
                stride,
                padding,
                groups,
            } => {
                let k = self.kernel_of(node, weight)?;
                let mut ins = vec![x, weight.clone()];
                if let Some(b) = bias {
                    ins.push(b.clone());
                }
                let (s, p) = (*stride as i64, *padding as i64);
                let attrs = vec![
                    attr_ints("dilations", vec![1, 1]),
                    attr_int("group", *groups as i64),
                    attr_ints("kernel_shape", vec![k, k]),
                    attr_ints("pads", vec![p, p, p, p]),
                    attr_ints("strides", vec![s, s]),
                ];
                self.emit(name, "Conv", ins, out, attrs);
            }
            Op::BatchNorm {
                scale,
                bias,
                mean,
                var,
                eps,
                ..
            } => {
                let ins = vec![x, scale.clone(), bias.clone(), mean.clone(), var.clone()];
                self.emit(
                    name,
                    "BatchNormalization",
                    ins,
                    out,
                    vec![attr_float("epsilon", *eps)],
                );
            }
            Op::Relu => self.emit(name, "Relu", vec![x], out, Vec::new()),
            Op::Sigmoid => self.emit(name, "Sigmoid", vec![x], out, Vec::new()),
            Op::Clip { min, max } => {
                let lo = self.scalar(&name, "min", *min);
                let hi = self.scalar(&name, "max", *max);
                self.emit(name, "Clip", vec![x, lo, hi], out, Vec::new());
            }
            Op::Add => self.emit(name, "Add", inputs, out, Vec::new()),
            Op::Mul => self.emit(name, "Mul", inputs, out, Vec::new()),
            Op::AvgPool { kernel, stride } => {
                let (k, s) = (*kernel as i64, *stride as i64);
                let attrs = vec![
                    attr_int("ceil_mode", 0),
                    attr_ints("kernel_shape", vec![k, k]),
                    attr_ints("pads", vec![0, 0, 0, 0]),
                    attr_ints("strides", vec![s, s]),
                ];
                self.emit(name, "AveragePool", vec![x], out, attrs);
            }
            Op::GlobalAvgPool => self.emit(name, "GlobalAveragePool", vec![x], out, Vec::new()),
            Op::Upsample2x => {
                let scales = self.constant(
                    &name,
                    "scales",
                    &[4],
                    &[1.0, 1.0, UPSAMPLE_FACTOR, UPSAMPLE_FACTOR],
                );
                let attrs = vec![
                    attr_string("coordinate_transformation_mode", "half_pixel"),
                    attr_string("mode", "linear"),
                ];
                self.emit(name, "Resize", vec![x, String::new(), scales], out, attrs);
            }
            Op::Flatten => {
                self.emit(name, "Flatten", vec![x], out, vec![attr_int("axis", 1)]);
            }
            Op::Gemm { weight, bias } => {
                let attrs = vec![
                    attr_float("alpha", 1.0),
                    attr_float("beta", 1.0),
                    attr_int("transA", 0),
                    attr_int("transB", 1),
                ];
                self.emit(
                    name,
                    "Gemm",
                    vec![x, weight.clone(), bias.clone()],
                    out,
                    attrs,
                );
            }
            Op::L2Normalize { eps } => {
                let norm = format!("{name}/norm");
                let clamped = format!("{name}/clamped");
                let eps_c = self.scalar(&name, "eps", *eps);
                self.emit(
                    norm.clone(),
                    "ReduceL2",
                    vec![x.clone()],
                    norm.clone(),
                    vec![attr_ints("axes", vec![1]), attr_int("keepdims", 1)],
                );
                self.emit(
                    clamped.clone(),
                    "Max",
                    vec![norm, eps_c],
                    clamped.clone(),
                    Vec::new(),
                );
                self.emit(name, "Div", vec![x, clamped], out, Vec::new());
            }
            Op::Gem { p, eps } => {
                let clamped = format!("{name}/clamped");
                let pow = format!("{name}/pow");
                let mean = format!("{name}/mean");
                let eps_c = self.scalar(&name, "eps", *eps);
                let p_c = self.scalar(&name, "p", *p);
                let inv_p = self.scalar(&name, "inv_p", 1.0 / *p);
                self.emit(
                    clamped.clone(),
                    "Clip",
                    vec![x, eps_c],
                    clamped.clone(),
                    Vec::new(),
                );
                self.emit(
                    pow.clone(),
                    "Pow",
                    vec![clamped, p_c],
                    pow.clone(),
                    Vec::new(),
                );
                self.emit(
                    mean.clone(),
                    "GlobalAveragePool",
                    vec![pow],
                    mean.clone(),
                    Vec::new(),
                );
                self.emit(name, "Pow", vec![mean, inv_p], out, Vec::new());
            }
            Op::Concat { axis } => {
                self.emit(
                    name,
                    "Concat",
                    inputs,
                    out,
                    vec![attr_int("axis", *axis as i64)],
                );
            }
        }
        Ok(())
    }
}

/// The names of the real inputs of a decoded graph (initializers excluded),
/// with their dims as contract [`Dim`]s (`dim_param` -> dynamic, multiple of 1).
pub(crate) fn graph_inputs(proto: &ModelProto) -> Vec<(String, Option<Vec<Dim>>)> {
    let Some(g) = proto.graph.as_ref() else {
        return Vec::new();
    };
    let inits: std::collections::BTreeSet<&str> =
        g.initializer.iter().map(|t| t.name.as_str()).collect();
    g.input
        .iter()
        .filter(|v| !inits.contains(v.name.as_str()))
        .map(|v| (v.name.clone(), value_dims(v)))
        .collect()
}

/// The output names of a decoded graph.
pub(crate) fn graph_outputs(proto: &ModelProto) -> Vec<String> {
    proto
        .graph
        .as_ref()
        .map(|g| g.output.iter().map(|v| v.name.clone()).collect())
        .unwrap_or_default()
}

fn value_dims(v: &ValueInfoProto) -> Option<Vec<Dim>> {
    let Some(pb::TypeProto {
        value: Some(type_proto::Value::TensorType(t)),
        ..
    }) = &v.r#type
    else {
        return None;
    };
    let shape = t.shape.as_ref()?;
    Some(
        shape
            .dim
            .iter()
            .map(|d| match &d.value {
                Some(dimension::Value::DimValue(n)) if *n >= 0 => Dim::Fixed(*n as usize),
                Some(dimension::Value::DimParam(p)) => Dim::Dynamic {
                    name: p.clone(),
                    multiple_of: 1,
                },
                _ => Dim::Dynamic {
                    name: "?".into(),
                    multiple_of: 1,
                },
            })
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::contract::{CONTRACT_VERSION, Normalisation, TensorSpec};
    use crate::graph::GraphBuilder;

    pub(crate) fn contract(channels: usize) -> ModelContract {
        ModelContract {
            version: CONTRACT_VERSION,
            task: "test".into(),
            architecture: "test".into(),
            inputs: vec![TensorSpec {
                name: "x".into(),
                shape: vec![
                    Dim::Dynamic {
                        name: "N".into(),
                        multiple_of: 1,
                    },
                    Dim::Fixed(channels),
                    Dim::Dynamic {
                        name: "H".into(),
                        multiple_of: 2,
                    },
                    Dim::Dynamic {
                        name: "W".into(),
                        multiple_of: 1,
                    },
                ],
                normalisation: Some(Normalisation::unit(channels)),
                description: "test input".into(),
            }],
            outputs: Vec::new(),
            extra: serde_json::json!({"k": 1}),
        }
    }

    fn small_graph() -> Graph {
        let mut b = GraphBuilder::new("small", 7, contract(3));
        let x = b.input("x", 3);
        let c = b.conv("c", &x, 4, 3, 1, 1, true);
        let n = b.batch_norm("bn", &c);
        let r = b.relu("r", &n);
        let u = b.upsample2x("up", &r);
        let g = b.gem("gem", &u, 3.0);
        b.output(&g);
        b.finish().unwrap()
    }

    #[test]
    fn export_is_deterministic() {
        let g = small_graph();
        let a = to_onnx_bytes(&g).unwrap();
        let b = to_onnx_bytes(&g.clone()).unwrap();
        assert_eq!(a, b);
        // A changed parameter changes the bytes.
        let mut g2 = g.clone();
        g2.params.get_mut("c.weight").unwrap().data[0] += 1.0;
        assert_ne!(a, to_onnx_bytes(&g2).unwrap());
    }

    #[test]
    fn proto_fields_and_contract_round_trip() {
        let g = small_graph();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.onnx");
        write_onnx(&g, &path).unwrap();
        assert_eq!(read_contract(&path).unwrap(), g.contract);
        let proto = ModelProto::decode(&*std::fs::read(&path).unwrap()).unwrap();
        assert_eq!(proto.ir_version, 8);
        assert_eq!(proto.producer_name, "skyloc");
        assert_eq!(proto.opset_import[0].version, 17);
        assert!(proto.opset_import[0].domain.is_empty());
        let inputs = graph_inputs(&proto);
        assert_eq!(inputs.len(), 1);
        assert_eq!(inputs[0].1.as_ref().unwrap()[1], Dim::Fixed(3));
        assert_eq!(graph_outputs(&proto), vec!["gem".to_string()]);
        let ops: Vec<&str> = proto
            .graph
            .as_ref()
            .unwrap()
            .node
            .iter()
            .map(|n| n.op_type.as_str())
            .collect();
        assert_eq!(
            ops,
            [
                "Conv",
                "BatchNormalization",
                "Relu",
                "Resize",
                "Clip",
                "Pow",
                "GlobalAveragePool",
                "Pow"
            ]
        );
        // No temp file is left behind.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn default_input_shape_without_contract_spec() {
        let mut c = contract(2);
        c.inputs.clear();
        let mut b = GraphBuilder::new("g", 1, c);
        let x = b.input("x", 2);
        let r = b.relu("r", &x);
        b.output(&r);
        let proto = to_model_proto(&b.finish().unwrap()).unwrap();
        let dims = graph_inputs(&proto)[0].1.clone().unwrap();
        let want = |n: &str| Dim::Dynamic {
            name: n.into(),
            multiple_of: 1,
        };
        assert_eq!(dims, vec![want("N"), Dim::Fixed(2), want("H"), want("W")]);
    }

    #[test]
    fn initializers_read_back_exactly() {
        let g = small_graph();
        let bytes = to_onnx_bytes(&g).unwrap();
        let back = read_initializers(&bytes, Path::new("mem.onnx")).unwrap();
        for (k, v) in &g.params {
            if g.nodes
                .iter()
                .any(|n| n.op.param_names().contains(&k.as_str()))
            {
                assert_eq!(back.get(k), Some(v), "{k}");
            }
        }
        assert!(read_initializers(b"junk", Path::new("junk.onnx")).is_err());
    }

    #[test]
    fn read_contract_errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let junk = dir.path().join("junk.onnx");
        std::fs::write(&junk, b"\xff\xff\xff not a model").unwrap();
        let e = read_contract(&junk).unwrap_err();
        assert!(matches!(e, Error::Model { .. }), "{e}");
        assert!(e.to_string().contains("junk.onnx"), "{e}");

        let empty = dir.path().join("empty.onnx");
        std::fs::write(&empty, b"").unwrap();
        assert!(matches!(
            read_contract(&empty).unwrap_err(),
            Error::Model { .. }
        ));

        // A valid model without our metadata key.
        let mut proto = to_model_proto(&small_graph()).unwrap();
        proto.metadata_props.clear();
        let foreign = dir.path().join("foreign.onnx");
        std::fs::write(&foreign, proto.encode_to_vec()).unwrap();
        let e = read_contract(&foreign).unwrap_err();
        assert!(e.to_string().contains(CONTRACT_KEY), "{e}");

        // An invalid contract.
        proto.metadata_props.push(StringStringEntryProto {
            key: CONTRACT_KEY.into(),
            value: "{\"version\": 1}".into(),
        });
        std::fs::write(&foreign, proto.encode_to_vec()).unwrap();
        assert!(matches!(
            read_contract(&foreign).unwrap_err(),
            Error::Model { .. }
        ));

        // Truncated.
        let bytes = to_onnx_bytes(&small_graph()).unwrap();
        let cut = dir.path().join("cut.onnx");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        assert!(matches!(
            read_contract(&cut).unwrap_err(),
            Error::Model { .. }
        ));

        let missing = dir.path().join("missing.onnx");
        assert!(matches!(
            read_contract(&missing).unwrap_err(),
            Error::Io { .. }
        ));
    }
}

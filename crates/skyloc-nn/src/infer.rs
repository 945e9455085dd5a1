//! Inference behind one trait: the tract backend (pure Rust, the default)
//! and ONNX Runtime (feature `onnxruntime`, loaded at run time from
//! `libonnxruntime.so`, see [`ort_library_path`]).
//!
//! A [`Model`] is an ONNX file written by [`crate::onnx`]: its
//! [`ModelContract`] is read from the metadata and every call to
//! [`Model::run`] checks the inputs against it before the engine sees them.

use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use crate::contract::{Dim, ModelContract};
use crate::tensor::Tensor;
use crate::{Error, Result};

#[cfg(feature = "onnxruntime")]
mod ort;
mod tract;

/// Environment variable naming the ONNX Runtime library (checked first).
pub const ENV_ORT_LIB: &str = "SKYLOC_ORT_LIB";
/// The `ort` crate's own environment variable for the library (checked second).
pub const ENV_ORT_DYLIB_PATH: &str = "ORT_DYLIB_PATH";
/// How to get the ONNX Runtime library, for error messages.
pub const ORT_INSTALL_HINT: &str = "install it with `pip install onnxruntime`; the library is \
     .../site-packages/onnxruntime/capi/libonnxruntime.so.* - point SKYLOC_ORT_LIB at it";

/// Which engine runs a model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BackendKind {
    /// tract (pure Rust, always available).
    #[default]
    Tract,
    /// ONNX Runtime (feature `onnxruntime`, library loaded at run time).
    OnnxRuntime,
}

impl BackendKind {
    /// The backend's name: "tract" or "onnxruntime".
    pub fn name(self) -> &'static str {
        match self {
            BackendKind::Tract => "tract",
            BackendKind::OnnxRuntime => "onnxruntime",
        }
    }
}

impl fmt::Display for BackendKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for BackendKind {
    type Err = Error;

    /// "tract", "onnxruntime" or "ort" (case-insensitive).
    fn from_str(s: &str) -> Result<Self> {
        match s.to_ascii_lowercase().as_str() {
            "tract" => Ok(BackendKind::Tract),
            "onnxruntime" | "ort" => Ok(BackendKind::OnnxRuntime),
            _ => Err(Error::Param {
                name: "backend",
                reason: format!("unknown backend {s:?} (expected tract, onnxruntime or ort)"),
            }),
        }
    }
}

/// How to load a model.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct InferOptions {
    /// The engine.
    pub backend: BackendKind,
    /// Intra-op threads; 0 = the engine's default. tract in this build is
    /// single-threaded and ignores it.
    pub threads: usize,
    /// The ONNX Runtime library; None = from the environment
    /// ([`ort_library_path`]).
    pub ort_library: Option<PathBuf>,
}

/// An inference engine holding one loaded model.
pub trait Engine: Send + Sync + fmt::Debug {
    /// The backend's name: "tract" or "onnxruntime".
    fn backend(&self) -> &'static str;
    /// Runs the model on `inputs` (graph input order); outputs in graph
    /// output order. Inputs are already checked against the contract.
    fn run(&self, inputs: &[Tensor]) -> Result<Vec<Tensor>>;
}

/// One model input as the checks see it.
#[derive(Debug, Clone)]
struct InputCheck {
    name: String,
    /// None when neither contract nor graph gives a shape.
    dims: Option<Vec<Dim>>,
}

/// A loaded model: its contract and an engine.
#[derive(Debug)]
pub struct Model {
    name: String,
    contract: ModelContract,
    inputs: Vec<InputCheck>,
    engine: Box<dyn Engine>,
}

impl Model {
    /// Loads the ONNX model at `path`.
    pub fn load(path: &Path, opts: &InferOptions) -> Result<Model> {
        let bytes = crate::onnx::read_model_file(path)?;
        Self::from_bytes(&bytes, &path.display().to_string(), opts)
    }

    /// Loads a model from ONNX bytes (e.g. `include_bytes!`); `name` stands
    /// for the file in errors.
    pub fn from_bytes(bytes: &[u8], name: &str, opts: &InferOptions) -> Result<Model> {
        let path = Path::new(name);
        let proto = crate::onnx::decode_model(bytes, path)?;
        let contract = crate::onnx::contract_of(&proto, path)?;
        let graph_inputs = crate::onnx::graph_inputs(&proto);
        let outputs = crate::onnx::graph_outputs(&proto);
        let inputs: Vec<InputCheck> = graph_inputs
            .iter()
            .map(|(n, dims)| InputCheck {
                name: n.clone(),
                dims: contract
                    .inputs
                    .iter()
                    .find(|s| &s.name == n)
                    .map(|s| s.shape.clone())
                    .or_else(|| dims.clone()),
            })
            .collect();
        let input_names: Vec<String> = inputs.iter().map(|i| i.name.clone()).collect();
        let engine: Box<dyn Engine> = match opts.backend {
            BackendKind::Tract => Box::new(tract::TractEngine::new(&proto, path)?),
            BackendKind::OnnxRuntime => ort_engine(bytes, path, input_names, outputs, opts)?,
        };
        Ok(Model {
            name: name.to_owned(),
            contract,
            inputs,
            engine,
        })
    }

    /// The model's name (its file, or the name given to [`Model::from_bytes`]).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The I/O contract from the model's metadata.
    pub fn contract(&self) -> &ModelContract {
        &self.contract
    }

    /// The backend's name: "tract" or "onnxruntime".
    pub fn backend(&self) -> &'static str {
        self.engine.backend()
    }

    /// Input names in graph order.
    pub fn input_names(&self) -> Vec<&str> {
        self.inputs.iter().map(|i| i.name.as_str()).collect()
    }

    /// Runs the model. Inputs are in graph order and checked first (count,
    /// rank, fixed dims, `multiple_of`): a mismatch is an [`Error::Input`]
    /// naming the model, the input and expected vs got.
    pub fn run(&self, inputs: &[Tensor]) -> Result<Vec<Tensor>> {
        self.check(inputs)?;
        self.engine.run(inputs)
    }

    fn input_err(&self, input: &str, reason: String) -> Error {
        Error::Input {
            model: self.name.clone(),
            input: input.to_owned(),
            reason,
        }
    }

    fn check(&self, inputs: &[Tensor]) -> Result<()> {
        if inputs.len() != self.inputs.len() {
            let names = self.input_names().join(", ");
            return Err(self.input_err(
                "*",
                format!(
                    "expected {} input(s) ({names}), got {}",
                    self.inputs.len(),
                    inputs.len()
                ),
            ));
        }
        for (spec, t) in self.inputs.iter().zip(inputs) {
            let n: usize = t.shape.iter().product();
            if n != t.data.len() {
                return Err(self.input_err(
                    &spec.name,
                    format!("shape {:?} needs {n} values, got {}", t.shape, t.data.len()),
                ));
            }
            if let Some(i) = t.shape.iter().position(|&d| d == 0) {
                return Err(self.input_err(
                    &spec.name,
                    format!("shape {:?}: dimension {i} is 0", t.shape),
                ));
            }
            let Some(dims) = &spec.dims else { continue };
            if dims.len() != t.shape.len() {
                return Err(self.input_err(
                    &spec.name,
                    format!(
                        "expected rank {} ({}), got shape {:?}",
                        dims.len(),
                        describe(dims),
                        t.shape
                    ),
                ));
            }
            for (axis, (d, &got)) in dims.iter().zip(&t.shape).enumerate() {
                match d {
                    Dim::Fixed(want) if *want != got => {
                        return Err(self.input_err(
                            &spec.name,
                            format!(
                                "axis {axis}: expected {want}, got {got} (shape {:?}, contract {})",
                                t.shape,
                                describe(dims)
                            ),
                        ));
                    }
                    Dim::Dynamic { name, multiple_of }
                        if *multiple_of > 1 && got % multiple_of != 0 =>
                    {
                        return Err(self.input_err(
                            &spec.name,
                            format!(
                                "axis {axis} ({name}): expected a multiple of {multiple_of}, got {got} (shape {:?})",
                                t.shape
                            ),
                        ));
                    }
                    _ => {}
                }
            }
        }
        Ok(())
    }
}

/// `[N, 3, H%8, W]`-style text of contract dims.
fn describe(dims: &[Dim]) -> String {
    let parts: Vec<String> = dims
        .iter()
        .map(|d| match d {
            Dim::Fixed(n) => n.to_string(),
            Dim::Dynamic { name, multiple_of } if *multiple_of > 1 => {
                format!("{name}%{multiple_of}")
            }
            Dim::Dynamic { name, .. } => name.clone(),
        })
        .collect();
    format!("[{}]", parts.join(", "))
}

#[cfg(feature = "onnxruntime")]
fn ort_engine(
    bytes: &[u8],
    path: &Path,
    inputs: Vec<String>,
    outputs: Vec<String>,
    opts: &InferOptions,
) -> Result<Box<dyn Engine>> {
    let lib = ort_library_path(opts)?;
    Ok(Box::new(ort::OrtEngine::new(
        bytes,
        path,
        &lib,
        inputs,
        outputs,
        opts.threads,
    )?))
}

#[cfg(not(feature = "onnxruntime"))]
fn ort_engine(
    _bytes: &[u8],
    _path: &Path,
    _inputs: Vec<String>,
    _outputs: Vec<String>,
    _opts: &InferOptions,
) -> Result<Box<dyn Engine>> {
    Err(Error::OnnxRuntime(
        "this build has no ONNX Runtime backend (rebuild skyloc-nn with feature `onnxruntime`)"
            .into(),
    ))
}

/// The ONNX Runtime library to load: `opts.ort_library`, else the
/// environment variable `SKYLOC_ORT_LIB`, else `ORT_DYLIB_PATH`. The first
/// one that is set is used and must exist; the error says what was tried
/// and how to install the library.
pub fn ort_library_path(opts: &InferOptions) -> Result<PathBuf> {
    let env = |k: &str| {
        std::env::var_os(k)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from)
    };
    let candidates = [
        ("InferOptions::ort_library", opts.ort_library.clone()),
        (ENV_ORT_LIB, env(ENV_ORT_LIB)),
        (ENV_ORT_DYLIB_PATH, env(ENV_ORT_DYLIB_PATH)),
    ];
    match candidates.iter().find(|(_, p)| p.is_some()) {
        Some((source, Some(p))) => {
            if p.is_file() {
                Ok(p.clone())
            } else {
                Err(Error::OnnxRuntime(format!(
                    "library {} (from {source}) does not exist; {ORT_INSTALL_HINT}",
                    p.display()
                )))
            }
        }
        _ => Err(Error::OnnxRuntime(format!(
            "no library given (tried InferOptions::ort_library, ${ENV_ORT_LIB}, \
             ${ENV_ORT_DYLIB_PATH}); {ORT_INSTALL_HINT}"
        ))),
    }
}

#[cfg(test)]
mod tests;

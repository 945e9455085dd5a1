//! The ONNX Runtime backend (feature `onnxruntime`). The library is loaded
//! at run time, once per process, from the path [`super::ort_library_path`]
//! finds; `ort::init()` (which panics without a library) is never used.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

use ort::session::Session;
use ort::value::Tensor as OrtTensor;

use super::Engine;
use crate::tensor::Tensor;
use crate::{Error, Result};

/// Backend name.
const BACKEND: &str = "onnxruntime";

/// The library this process loaded, once loaded.
static LOADED: Mutex<Option<PathBuf>> = Mutex::new(None);

fn infer_err(e: impl std::fmt::Display) -> Error {
    Error::Inference {
        backend: BACKEND,
        reason: e.to_string(),
    }
}

/// Loads the ONNX Runtime library at `lib` unless this process already did;
/// a different path later is an error (one library per process).
pub(crate) fn ensure_loaded(lib: &Path) -> Result<()> {
    let mut loaded = LOADED
        .lock()
        .map_err(|_| Error::OnnxRuntime("library state poisoned".into()))?;
    if let Some(p) = loaded.as_ref() {
        if p == lib {
            return Ok(());
        }
        return Err(Error::OnnxRuntime(format!(
            "this process already loaded {}; cannot load {} as well",
            p.display(),
            lib.display()
        )));
    }
    if !lib.is_file() {
        return Err(Error::OnnxRuntime(format!(
            "library {} does not exist; {}",
            lib.display(),
            super::ORT_INSTALL_HINT
        )));
    }
    let builder = ort::init_from(lib).map_err(|e| {
        Error::OnnxRuntime(format!(
            "cannot load {}: {e}; {}",
            lib.display(),
            super::ORT_INSTALL_HINT
        ))
    })?;
    builder.with_name("skyloc").commit();
    *loaded = Some(lib.to_path_buf());
    Ok(())
}

/// One ONNX Runtime session.
pub(crate) struct OrtEngine {
    session: Mutex<Session>,
    inputs: Vec<String>,
    outputs: Vec<String>,
}

impl std::fmt::Debug for OrtEngine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("OrtEngine")
            .field("inputs", &self.inputs)
            .field("outputs", &self.outputs)
            .finish()
    }
}

impl OrtEngine {
    /// A session on the model `bytes` (`path` names it in errors), with
    /// `threads` intra-op threads when > 0.
    pub(crate) fn new(
        bytes: &[u8],
        path: &Path,
        lib: &Path,
        inputs: Vec<String>,
        outputs: Vec<String>,
        threads: usize,
    ) -> Result<Self> {
        ensure_loaded(lib)?;
        let model_err = |e: ort::Error| Error::Model {
            path: path.to_path_buf(),
            reason: format!("ONNX Runtime cannot load it: {e}"),
        };
        // No spin-waiting in the intra-op pool: a pipeline holds several
        // sessions (enhancer, EffiVGG, regressor) next to rayon's pool, and
        // idle threads that spin take the cores the running one needs.
        let mut builder = Session::builder()
            .and_then(|b| b.with_intra_op_spinning(false))
            .map_err(infer_err)?;
        if threads > 0 {
            builder = builder.with_intra_threads(threads).map_err(infer_err)?;
        }
        let session = builder.commit_from_memory(bytes).map_err(model_err)?;
        Ok(Self {
            session: Mutex::new(session),
            inputs,
            outputs,
        })
    }
}

impl Engine for OrtEngine {
    fn backend(&self) -> &'static str {
        BACKEND
    }

    fn run(&self, inputs: &[Tensor]) -> Result<Vec<Tensor>> {
        let mut values = Vec::with_capacity(inputs.len());
        for (name, t) in self.inputs.iter().zip(inputs) {
            let v = OrtTensor::from_array((t.shape.clone(), t.data.clone())).map_err(infer_err)?;
            values.push((name.as_str(), v));
        }
        let mut session = self.session.lock().map_err(infer_err)?;
        let out = session.run(values).map_err(infer_err)?;
        self.outputs
            .iter()
            .map(|name| {
                let v = out.get(name).ok_or_else(|| Error::Inference {
                    backend: BACKEND,
                    reason: format!("output {name} missing"),
                })?;
                let (shape, data) = v.try_extract_tensor::<f32>().map_err(infer_err)?;
                let shape = shape.iter().map(|&d| d.max(0) as usize).collect();
                Tensor::new(shape, data.to_vec())
            })
            .collect()
    }
}

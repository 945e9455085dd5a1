//! safetensors checkpoints: named f32 tensors plus string metadata.
//!
//! The metadata map is stored as one JSON string under [`META_KEY`] (a
//! sorted map), so that the same tensors and metadata give byte-identical
//! files (safetensors keeps its own metadata in a hash map).

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use super::write_atomic;
use crate::tensor::Tensor;
use crate::{Error, Result};

/// The safetensors metadata key holding our metadata map as JSON.
pub const META_KEY: &str = "skyloc";

/// Bytes per f32.
const F32_BYTES: usize = 4;

fn bad(path: &Path, reason: impl std::fmt::Display) -> Error {
    Error::Checkpoint {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

/// Writes `tensors` (f32) and `meta` to a safetensors file at `path`
/// (temporary file + rename).
pub fn save_checkpoint(
    path: &Path,
    tensors: &BTreeMap<String, Tensor>,
    meta: &BTreeMap<String, String>,
) -> Result<()> {
    let bytes: Vec<(String, Vec<u8>, Vec<usize>)> = tensors
        .iter()
        .map(|(k, t)| {
            if t.shape.iter().product::<usize>() != t.data.len() {
                return Err(bad(
                    path,
                    format!("tensor {k}: shape {:?} does not fit its data", t.shape),
                ));
            }
            let b = t.data.iter().flat_map(|v| v.to_le_bytes()).collect();
            Ok((k.clone(), b, t.shape.clone()))
        })
        .collect::<Result<_>>()?;
    let views = bytes
        .iter()
        .map(|(k, b, s)| {
            TensorView::new(Dtype::F32, s.clone(), b)
                .map(|v| (k.as_str(), v))
                .map_err(|e| bad(path, e))
        })
        .collect::<Result<Vec<_>>>()?;
    let meta_json = serde_json::to_string(meta).map_err(|e| bad(path, e))?;
    let info = HashMap::from([(META_KEY.to_owned(), meta_json)]);
    let out = safetensors::serialize(views, Some(info)).map_err(|e| bad(path, e))?;
    write_atomic(path, &out)
}

/// Reads a checkpoint written by [`save_checkpoint`]; any defect (missing
/// file, bad header, non-f32 tensor, bad metadata) is an
/// [`Error::Checkpoint`] naming the file.
#[allow(clippy::type_complexity)]
pub fn load_checkpoint(
    path: &Path,
) -> Result<(BTreeMap<String, Tensor>, BTreeMap<String, String>)> {
    let bytes = std::fs::read(path).map_err(|e| bad(path, e))?;
    let st = SafeTensors::deserialize(&bytes).map_err(|e| bad(path, e))?;
    let mut tensors = BTreeMap::new();
    for (name, view) in st.iter() {
        if view.dtype() != Dtype::F32 {
            return Err(bad(
                path,
                format!("tensor {name} is {:?}, expected F32", view.dtype()),
            ));
        }
        let data: Vec<f32> = view
            .data()
            .chunks_exact(F32_BYTES)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        let t = Tensor::new(view.shape().to_vec(), data).map_err(|e| bad(path, e))?;
        tensors.insert(name.to_owned(), t);
    }
    let (_, header) = SafeTensors::read_metadata(&bytes).map_err(|e| bad(path, e))?;
    let meta = match header.metadata().as_ref().and_then(|m| m.get(META_KEY)) {
        Some(j) => serde_json::from_str(j).map_err(|e| bad(path, format!("metadata: {e}")))?,
        None => header
            .metadata()
            .as_ref()
            .map(|m| m.iter().map(|(k, v)| (k.clone(), v.clone())).collect())
            .unwrap_or_default(),
    };
    Ok((tensors, meta))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn train_checkpoint_round_trip_and_corruption() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.safetensors");
        let mut t = BTreeMap::new();
        t.insert(
            "a.w".to_owned(),
            Tensor::new(vec![2, 2], vec![1.0, -2.5, 3.0, f32::MIN_POSITIVE]).unwrap(),
        );
        t.insert("b".to_owned(), Tensor::new(vec![1], vec![7.0]).unwrap());
        let mut m = BTreeMap::new();
        m.insert("digest".to_owned(), "abc".to_owned());
        m.insert("step".to_owned(), "10".to_owned());
        save_checkpoint(&p, &t, &m).unwrap();
        let first = std::fs::read(&p).unwrap();
        save_checkpoint(&p, &t, &m).unwrap();
        assert_eq!(first, std::fs::read(&p).unwrap(), "byte-identical");
        let (t2, m2) = load_checkpoint(&p).unwrap();
        assert_eq!(t2, t);
        assert_eq!(m2, m);
        // Truncated file.
        std::fs::write(&p, &first[..first.len() / 2]).unwrap();
        match load_checkpoint(&p) {
            Err(Error::Checkpoint { path, .. }) => assert_eq!(path, p),
            other => panic!("expected a checkpoint error, got {other:?}"),
        }
        // Garbage header.
        std::fs::write(&p, b"\xff\xff\xff\xff\xff\xff\xff\x7fnot json").unwrap();
        assert!(matches!(load_checkpoint(&p), Err(Error::Checkpoint { .. })));
        // Missing file.
        assert!(matches!(
            load_checkpoint(&dir.path().join("none")),
            Err(Error::Checkpoint { .. })
        ));
    }
}

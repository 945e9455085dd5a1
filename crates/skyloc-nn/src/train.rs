//! CPU training with candle: the [`CandleGraph`] interpreter of a
//! [`crate::Graph`], our own [`AdamW`] (with serialisable state), a
//! [`CosineSchedule`], safetensors checkpoints and the resumable, seeded
//! [`train`] loop.
//!
//! candle types appear in this module's API on purpose: it is the training
//! module. Everything else in skyloc-nn speaks [`crate::Tensor`].

mod checkpoint;
mod graph;
mod optim;
mod run;
mod schedule;

pub use checkpoint::{load_checkpoint, save_checkpoint};
pub use graph::CandleGraph;
pub use optim::{AdamW, AdamWParams};
pub use run::{LogRecord, StepOutput, TrainConfig, TrainReport, context_digest, train};
pub use schedule::CosineSchedule;

use std::path::Path;

use candle_core::{DType, Device};

use crate::tensor::Tensor;
use crate::{Error, Result};

/// A skyloc [`Tensor`] as an f32 candle tensor on `dev`.
pub fn to_candle(t: &Tensor, dev: &Device) -> Result<candle_core::Tensor> {
    let n: usize = t.shape.iter().product();
    if n != t.data.len() {
        return Err(Error::train(format!(
            "tensor of shape {:?} holds {} values, expected {n}",
            t.shape,
            t.data.len()
        )));
    }
    candle_core::Tensor::from_slice(&t.data, t.shape.as_slice(), dev).map_err(Error::train)
}

/// A candle tensor (any float dtype, any device) as a skyloc f32 [`Tensor`].
pub fn from_candle(t: &candle_core::Tensor) -> Result<Tensor> {
    let shape = t.dims().to_vec();
    let data = t
        .to_dtype(DType::F32)
        .and_then(|x| x.flatten_all())
        .and_then(|x| x.to_vec1::<f32>())
        .map_err(Error::train)?;
    Tensor::new(shape, data)
}

/// Writes `bytes` to `path` through a temporary file in the same folder and
/// a rename, so a reader never sees a half-written file.
pub(crate) fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".to_owned());
    let tmp = path.with_file_name(format!(".{name}.tmp{}", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        Error::io(path, e)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn train_tensor_round_trip() {
        let t = Tensor::new(vec![2, 3], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap();
        let c = to_candle(&t, &Device::Cpu).unwrap();
        assert_eq!(c.dims(), &[2, 3]);
        assert_eq!(from_candle(&c).unwrap(), t);
        let bad = Tensor {
            shape: vec![2, 2],
            data: vec![1.0],
        };
        assert!(to_candle(&bad, &Device::Cpu).is_err());
    }
}

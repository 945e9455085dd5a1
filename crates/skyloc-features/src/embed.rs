//! Embedding images with a retrieval model (inference only: no training
//! code, no candle): batched descriptors of an [`ImageStack`], and the
//! raw-pixel thumbnail baseline.

use skyloc_nn::Tensor;
use skyloc_nn::infer::Model;

use crate::Result;
use crate::data::ImageStack;

/// Cells per side of the raw-pixel baseline thumbnail.
pub const THUMB_CELLS: usize = 16;
/// Images per inference call when embedding.
pub const EMBED_BATCH: usize = 16;

/// Embeds every image of `stack` with `model` (batches of [`EMBED_BATCH`]):
/// `[len, D]` row-major.
pub fn embed_stack(model: &Model, stack: &ImageStack) -> Result<(Vec<f32>, usize)> {
    let n = stack.stride();
    let mut out = Vec::new();
    let mut dim = 0;
    let mut i = 0;
    while i < stack.len {
        let b = EMBED_BATCH.min(stack.len - i);
        let t = Tensor::new(
            vec![b, 3, stack.size, stack.size],
            stack.data[i * n..(i + b) * n].to_vec(),
        )?;
        let d = model.run(&[t])?.swap_remove(0);
        dim = *d.shape.last().unwrap_or(&0);
        out.extend_from_slice(&d.data);
        i += b;
    }
    Ok((out, dim))
}

/// The raw-pixel baseline: per image, the mean of each channel over a
/// `THUMB_CELLS x THUMB_CELLS` grid of cells, minus the thumbnail mean,
/// L2-normalised. `[len, 3 * THUMB_CELLS^2]`.
pub fn thumbnail_descriptors(stack: &ImageStack) -> (Vec<f32>, usize) {
    let s = stack.size;
    let cell = (s / THUMB_CELLS).max(1);
    let g = s / cell;
    let dim = 3 * g * g;
    let mut out = Vec::with_capacity(stack.len * dim);
    for i in 0..stack.len {
        let img = stack.image(i);
        let mut v = vec![0.0f64; dim];
        for c in 0..3 {
            for y in 0..g * cell {
                for x in 0..g * cell {
                    v[(c * g + y / cell) * g + x / cell] += f64::from(img[(c * s + y) * s + x]);
                }
            }
        }
        let mean = v.iter().sum::<f64>() / dim as f64;
        let norm = v
            .iter()
            .map(|a| (a - mean).powi(2))
            .sum::<f64>()
            .sqrt()
            .max(1e-12);
        out.extend(v.iter().map(|a| ((a - mean) / norm) as f32));
    }
    (out, dim)
}

//! The before/after picture of docs/ENHANCE.md: held-out procedural frames
//! (rendered by skyloc-sim, so no third-party pixels), one row per frame,
//! columns low-light | adaptive gamma | CLAHE | model | reference.
//!
//! `cargo run -p skyloc-enhance --example figure_enhance -- MODEL.onnx
//! DATA_CACHE_DIR OUT.jpg [ROWS]` (the format follows the extension).

use std::path::PathBuf;

use skyloc_enhance::baseline::{ClaheParams, DEFAULT_GAMMA_TARGET, adaptive_gamma, clahe};
use skyloc_enhance::data::{DataParams, PairedSet};
use skyloc_enhance::enhance::InferOptions;
use skyloc_enhance::frame::{BitDepth, write_image};
use skyloc_enhance::{EnhanceParams, Enhancer, Error, Frame, Result};

/// Rows when not given.
const DEFAULT_ROWS: usize = 3;
/// White gap between tiles, pixels.
const GAP: usize = 4;
/// Columns of the figure.
const COLUMNS: usize = 5;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let [_, model, cache, out, ..] = args.as_slice() else {
        return Err(Error::param(
            "args",
            "usage: figure_enhance MODEL.onnx DATA_CACHE_DIR OUT.png [ROWS]",
        ));
    };
    let rows = args
        .get(4)
        .and_then(|s| s.parse().ok())
        .unwrap_or(DEFAULT_ROWS);
    let params = EnhanceParams {
        gate_luminance: 1.0,
        ..EnhanceParams::default()
    };
    let enh = Enhancer::load(&PathBuf::from(model), &InferOptions::default(), params)?;
    let set = PairedSet::load_or_render(&DataParams::default(), &PathBuf::from(cache))?;
    let pairs = set.heldout_pairs(skyloc_enhance::train::DEFAULT_EVAL_SEED)?;
    let pairs = &pairs[..rows.min(pairs.len())];
    let Some((first, _)) = pairs.first() else {
        return Err(Error::param("rows", "no held-out frames"));
    };
    let (w, h) = (first.width, first.height);
    let (fw, fh) = (
        COLUMNS * w + (COLUMNS - 1) * GAP,
        pairs.len() * h + (pairs.len() - 1) * GAP,
    );
    let mut fig = Frame::new(fw, fh, 3, vec![1.0; fw * fh * 3])?;
    for (r, (low, clean)) in pairs.iter().enumerate() {
        let cells = [
            low.clone(),
            adaptive_gamma(low, DEFAULT_GAMMA_TARGET)?,
            clahe(low, &ClaheParams::default())?,
            enh.enhance(low)?.0,
            clean.clone(),
        ];
        for (c, cell) in cells.iter().enumerate() {
            let cell = cell.to_rgb();
            let (x0, y0) = (c * (w + GAP), r * (h + GAP));
            for y in 0..h {
                let src = &cell.data[y * w * 3..(y + 1) * w * 3];
                let dst = ((y0 + y) * fw + x0) * 3;
                fig.data[dst..dst + w * 3].copy_from_slice(src);
            }
        }
    }
    write_image(&PathBuf::from(out), &fig, BitDepth::Eight)?;
    println!("wrote {out} ({fw}x{fh}: low-light | gamma | CLAHE | model | reference)");
    Ok(())
}

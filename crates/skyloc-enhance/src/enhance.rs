//! The enhancer: luminance gate, strength knob, reflect padding, tiling with
//! linear blending, grey and RGB, and the shipped model.

use std::path::Path;
use std::time::Instant;

use serde::{Deserialize, Serialize};
use skyloc_nn::Tensor;
pub use skyloc_nn::infer::{BackendKind, InferOptions, Model};

use crate::frame::Frame;
use crate::model::{self, RGB};
use crate::{Error, Result};

/// The shipped model (trained by `skyloc train enhance`).
pub const BUILTIN_MODEL: &[u8] = include_bytes!("../model/enhance.onnx");
/// The shipped model's training configuration.
pub const BUILTIN_CONFIG: &str = include_str!("../model/config.json");
/// The shipped model's training metrics and held-out evaluation.
pub const BUILTIN_METRICS: &str = include_str!("../model/metrics.json");
/// Name of the shipped model in messages.
pub const BUILTIN_NAME: &str = "builtin:enhance.onnx";

/// Default mean luminance above which a frame passes through unchanged.
pub const DEFAULT_GATE_LUMINANCE: f32 = 0.35;
/// Default tile size (pixels; frames up to this size run in one piece).
pub const DEFAULT_TILE: usize = 512;
/// Default tile overlap (pixels).
pub const DEFAULT_OVERLAP: usize = 32;

/// Enhancer settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EnhanceParams {
    /// Blend between input (0) and model output (1), in `[0, 1]`.
    pub strength: f32,
    /// Frames with a mean luminance above this pass through unchanged
    /// (`>= 1` disables the gate).
    pub gate_luminance: f32,
    /// Tile size: larger frames run in overlapping tiles (bounded memory);
    /// a multiple of 4, at least 16.
    pub tile: usize,
    /// Overlap of neighbouring tiles, blended linearly; `< tile / 2`.
    pub overlap: usize,
}

impl Default for EnhanceParams {
    fn default() -> Self {
        Self {
            strength: 1.0,
            gate_luminance: DEFAULT_GATE_LUMINANCE,
            tile: DEFAULT_TILE,
            overlap: DEFAULT_OVERLAP,
        }
    }
}

/// Smallest tile.
const MIN_TILE: usize = 16;

impl EnhanceParams {
    /// Errors unless every field is in its domain.
    pub fn validate(&self) -> Result<()> {
        if !(0.0..=1.0).contains(&self.strength) {
            return Err(Error::param(
                "strength",
                format!("{} must be in [0, 1]", self.strength),
            ));
        }
        if !(self.gate_luminance.is_finite() && self.gate_luminance >= 0.0) {
            return Err(Error::param(
                "gate_luminance",
                format!("{} must be >= 0", self.gate_luminance),
            ));
        }
        if self.tile < MIN_TILE || !self.tile.is_multiple_of(model::MULTIPLE_OF) {
            return Err(Error::param(
                "tile",
                format!(
                    "{} must be a multiple of {} and at least {MIN_TILE}",
                    self.tile,
                    model::MULTIPLE_OF
                ),
            ));
        }
        if self.overlap * 2 >= self.tile {
            return Err(Error::param(
                "overlap",
                format!("{} must be below half the tile {}", self.overlap, self.tile),
            ));
        }
        Ok(())
    }
}

/// What one call did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnhanceReport {
    /// True when the frame was bright enough to pass through unchanged.
    pub gated: bool,
    /// Mean luminance of the input.
    pub mean_luminance_before: f32,
    /// Mean luminance of the output.
    pub mean_luminance_after: f32,
    /// Model runs (tiles).
    pub tiles: usize,
    /// Wall time, milliseconds.
    pub ms: f64,
}

/// The enhancer: a loaded model and its settings.
#[derive(Debug)]
pub struct Enhancer {
    /// The model.
    pub model: Model,
    /// The settings.
    pub params: EnhanceParams,
}

impl Enhancer {
    /// Wraps a loaded model; errors when its contract is not an enhancer's.
    pub fn new(model: Model, params: EnhanceParams) -> Result<Self> {
        params.validate()?;
        model::check_contract(model.contract(), &model_name(&model))?;
        Ok(Self { model, params })
    }

    /// The shipped model.
    pub fn builtin(opts: &InferOptions, params: EnhanceParams) -> Result<Self> {
        let m = Model::from_bytes(BUILTIN_MODEL, BUILTIN_NAME, opts)?;
        Self::new(m, params)
    }

    /// A model file.
    pub fn load(path: &Path, opts: &InferOptions, params: EnhanceParams) -> Result<Self> {
        let m = Model::load(path, opts)?;
        model::check_contract(m.contract(), &path.display().to_string())?;
        Self::new(m, params)
    }

    /// Enhances one frame.
    pub fn enhance(&self, frame: &Frame) -> Result<(Frame, EnhanceReport)> {
        let multiple = model::required_multiple(self.model.contract());
        enhance_with(
            &|t: &Tensor| {
                let mut out = self.model.run(std::slice::from_ref(t))?;
                if out.is_empty() {
                    return Err(Error::Model {
                        model: model_name(&self.model),
                        reason: "the model returned no output".into(),
                    });
                }
                Ok(out.swap_remove(0))
            },
            multiple,
            frame,
            &self.params,
        )
    }
}

fn model_name(m: &Model) -> String {
    format!("{} ({})", m.contract().architecture, m.backend())
}

/// The enhancement pipeline around any `run` (NCHW `[1,3,H,W]` in, same
/// shape out): gate, grey -> RGB, reflect padding to `multiple`, tiling
/// with linear blending, strength, clamp, RGB -> grey.
pub fn enhance_with(
    run: &dyn Fn(&Tensor) -> Result<Tensor>,
    multiple: usize,
    frame: &Frame,
    params: &EnhanceParams,
) -> Result<(Frame, EnhanceReport)> {
    params.validate()?;
    let t0 = Instant::now();
    let before = frame.mean_luminance();
    if before > params.gate_luminance {
        return Ok((
            frame.clone(),
            EnhanceReport {
                gated: true,
                mean_luminance_before: before,
                mean_luminance_after: before,
                tiles: 0,
                ms: t0.elapsed().as_secs_f64() * 1e3,
            },
        ));
    }
    let rgb = frame.to_rgb();
    let m = multiple.max(1);
    let (w, h) = (rgb.width, rgb.height);
    let (pw, ph) = (w.div_ceil(m) * m, h.div_ceil(m) * m);
    let planar = to_planar_padded(&rgb, pw, ph);
    let tile = params.tile.div_ceil(m) * m;
    let (xs, tw) = tile_starts(pw, tile, params.overlap);
    let (ys, th) = tile_starts(ph, tile, params.overlap);
    let mut acc = vec![0f32; RGB * pw * ph];
    let mut wsum = vec![0f32; pw * ph];
    let wx = ramp(tw, params.overlap, xs.len() > 1);
    let wy = ramp(th, params.overlap, ys.len() > 1);
    let mut tiles = 0;
    for &y0 in &ys {
        for &x0 in &xs {
            let mut data = Vec::with_capacity(RGB * tw * th);
            for c in 0..RGB {
                for y in y0..y0 + th {
                    let s = (c * ph + y) * pw + x0;
                    data.extend_from_slice(&planar[s..s + tw]);
                }
            }
            let input = Tensor::new(vec![1, RGB, th, tw], data)?;
            let out = run(&input)?;
            if out.shape != input.shape {
                return Err(Error::Model {
                    model: "enhancer".into(),
                    reason: format!(
                        "output shape {:?} differs from the input {:?}",
                        out.shape, input.shape
                    ),
                });
            }
            tiles += 1;
            for (y, &wyv) in wy.iter().enumerate().take(th) {
                for (x, &wxv) in wx.iter().enumerate().take(tw) {
                    let wgt = wyv * wxv;
                    let p = (y0 + y) * pw + x0 + x;
                    wsum[p] += wgt;
                    for c in 0..RGB {
                        acc[c * pw * ph + p] += wgt * out.data[(c * th + y) * tw + x];
                    }
                }
            }
        }
    }
    let s = params.strength;
    let mut data = Vec::with_capacity(RGB * w * h);
    for y in 0..h {
        for x in 0..w {
            let p = y * pw + x;
            for c in 0..RGB {
                let inp = rgb.data[(y * w + x) * RGB + c];
                let model = acc[c * pw * ph + p] / wsum[p].max(f32::MIN_POSITIVE);
                let v = if model.is_finite() { model } else { inp };
                data.push((inp + s * (v - inp)).clamp(0.0, 1.0));
            }
        }
    }
    let mut out = Frame::new(w, h, RGB, data)?;
    if frame.channels == 1 {
        out = out.to_grey();
    }
    let after = out.mean_luminance();
    Ok((
        out,
        EnhanceReport {
            gated: false,
            mean_luminance_before: before,
            mean_luminance_after: after,
            tiles,
            ms: t0.elapsed().as_secs_f64() * 1e3,
        },
    ))
}

/// Reflect (`BORDER_REFLECT_101`) index into `0..n`.
fn reflect(i: usize, n: usize) -> usize {
    if n == 1 || i < n {
        return i.min(n - 1);
    }
    let period = 2 * (n - 1);
    let m = i % period;
    if m < n { m } else { period - m }
}

/// Planar `[3, ph, pw]` copy, reflect-padded on the right and bottom.
fn to_planar_padded(f: &Frame, pw: usize, ph: usize) -> Vec<f32> {
    let mut out = vec![0f32; RGB * pw * ph];
    for c in 0..RGB {
        for y in 0..ph {
            let sy = reflect(y, f.height);
            for x in 0..pw {
                let sx = reflect(x, f.width);
                out[(c * ph + y) * pw + x] = f.data[(sy * f.width + sx) * RGB + c];
            }
        }
    }
    out
}

/// Tile starts along an axis of length `n` and the tile length: one tile
/// when `n <= tile`, else starts every `tile - overlap`, the last aligned
/// to the end.
fn tile_starts(n: usize, tile: usize, overlap: usize) -> (Vec<usize>, usize) {
    if n <= tile {
        return (vec![0], n);
    }
    let step = tile - overlap;
    let mut v: Vec<usize> = (0..)
        .map(|i| i * step)
        .take_while(|&s| s + tile < n)
        .collect();
    v.push(n - tile);
    (v, tile)
}

/// Blend weights along a tile: a linear ramp over `overlap` pixels at both
/// ends (always positive), flat 1 inside; all 1 when there is one tile.
fn ramp(n: usize, overlap: usize, tiled: bool) -> Vec<f32> {
    (0..n)
        .map(|i| {
            if !tiled || overlap == 0 {
                1.0
            } else {
                let r = (overlap + 1) as f32;
                ((i + 1) as f32 / r).min((n - i) as f32 / r).min(1.0)
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use skyloc_nn::rng::SplitMix64;

    fn random_frame(w: usize, h: usize, c: usize, scale: f32, seed: u64) -> Frame {
        let mut rng = SplitMix64::new(seed);
        let d = (0..w * h * c)
            .map(|_| scale * rng.uniform() as f32)
            .collect();
        Frame::new(w, h, c, d).unwrap()
    }

    /// A pixel-wise "model" (x -> min(1, 2x + 0.1)): tiling and padding must
    /// not change its result anywhere.
    fn pointwise(t: &Tensor) -> Result<Tensor> {
        Ok(Tensor {
            shape: t.shape.clone(),
            data: t.data.iter().map(|v| (2.0 * v + 0.1).min(1.0)).collect(),
        })
    }

    #[test]
    fn tiling_padding_and_strength_match_a_direct_computation() {
        let f = random_frame(61, 45, 3, 0.3, 1);
        let p = EnhanceParams {
            tile: 16,
            overlap: 4,
            gate_luminance: 1.0,
            strength: 0.5,
        };
        let (out, rep) = enhance_with(&pointwise, 4, &f, &p).unwrap();
        assert!(!rep.gated && rep.tiles > 4, "{rep:?}");
        for (a, b) in f.data.iter().zip(&out.data) {
            let want = a + 0.5 * ((2.0 * a + 0.1).min(1.0) - a);
            assert!((want - b).abs() < 1e-5, "{want} vs {b}");
        }
        assert!(rep.mean_luminance_after > rep.mean_luminance_before);
    }

    #[test]
    fn tiles_blend_a_non_local_model_smoothly_and_shapes_follow_the_multiple() {
        // A "model" that adds the tile's mean: blending keeps the result
        // within the range of the tile means.
        let mean_model = |t: &Tensor| -> Result<Tensor> {
            assert_eq!(t.shape[2] % 4, 0);
            assert_eq!(t.shape[3] % 4, 0);
            let m = t.data.iter().sum::<f32>() / t.data.len() as f32;
            Ok(Tensor {
                shape: t.shape.clone(),
                data: vec![m; t.data.len()],
            })
        };
        let f = random_frame(50, 37, 1, 0.2, 2);
        let p = EnhanceParams {
            tile: 24,
            overlap: 8,
            gate_luminance: 1.0,
            strength: 1.0,
        };
        let (out, _) = enhance_with(&mean_model, 4, &f, &p).unwrap();
        assert_eq!((out.width, out.height, out.channels), (50, 37, 1));
        assert!(out.data.iter().all(|&v| (0.0..0.2).contains(&v)));
    }

    #[test]
    fn bright_frames_pass_through_and_bad_params_are_rejected() {
        let f = random_frame(8, 8, 3, 1.0, 3);
        let (out, rep) = enhance_with(&pointwise, 4, &f, &EnhanceParams::default()).unwrap();
        assert!(rep.gated);
        assert_eq!(out, f);
        for p in [
            EnhanceParams {
                strength: 1.5,
                ..EnhanceParams::default()
            },
            EnhanceParams {
                tile: 30,
                ..EnhanceParams::default()
            },
            EnhanceParams {
                overlap: 300,
                ..EnhanceParams::default()
            },
        ] {
            assert!(enhance_with(&pointwise, 4, &f, &p).is_err());
        }
    }

    #[test]
    fn the_untrained_network_runs_through_the_pipeline() {
        let g = crate::model::build(&crate::model::EnhanceNetParams::default()).unwrap();
        let run = |t: &Tensor| -> Result<Tensor> {
            Ok(skyloc_nn::reference::run(&g, std::slice::from_ref(t))?.swap_remove(0))
        };
        let f = random_frame(10, 6, 3, 0.1, 4);
        let (out, rep) = enhance_with(&run, 4, &f, &EnhanceParams::default()).unwrap();
        assert_eq!((out.width, out.height), (10, 6));
        assert_eq!(rep.tiles, 1);
    }

    #[test]
    fn the_exported_model_matches_the_reference_interpreter() {
        let g = crate::model::build(&crate::model::EnhanceNetParams::default()).unwrap();
        let bytes = skyloc_nn::onnx::to_onnx_bytes(&g).unwrap();
        let m = Model::from_bytes(&bytes, "untrained", &InferOptions::default()).unwrap();
        let p = EnhanceParams {
            gate_luminance: 1.0,
            tile: 16,
            overlap: 4,
            ..EnhanceParams::default()
        };
        let enh = Enhancer::new(m, p.clone()).unwrap();
        let f = random_frame(22, 18, 3, 0.2, 5);
        let (got, rep) = enh.enhance(&f).unwrap();
        assert!(rep.tiles > 1);
        let run = |t: &Tensor| -> Result<Tensor> {
            Ok(skyloc_nn::reference::run(&g, std::slice::from_ref(t))?.swap_remove(0))
        };
        let (want, _) = enhance_with(&run, 4, &f, &p).unwrap();
        let d = got
            .data
            .iter()
            .zip(&want.data)
            .fold(0f32, |m, (a, b)| m.max((a - b).abs()));
        assert!(d < 1e-4, "max diff {d}");
        // A model with another task is refused, naming the problem.
        let mut other = g.clone();
        other.contract.task = "embed".into();
        let bytes = skyloc_nn::onnx::to_onnx_bytes(&other).unwrap();
        let m = Model::from_bytes(&bytes, "other", &InferOptions::default()).unwrap();
        let e = Enhancer::new(m, EnhanceParams::default()).unwrap_err();
        assert!(
            skyloc_core::Classify::is_bad_input(&e) && e.to_string().contains("embed"),
            "{e}"
        );
    }

    #[test]
    fn the_builtin_model_loads_and_brightens() {
        let enh = Enhancer::builtin(&InferOptions::default(), EnhanceParams::default()).unwrap();
        let f = random_frame(32, 24, 3, 0.1, 6);
        let (out, rep) = enh.enhance(&f).unwrap();
        assert!(!rep.gated);
        assert!(out.mean_luminance() > f.mean_luminance(), "{rep:?}");
        let grey = f.to_grey();
        let (g, _) = enh.enhance(&grey).unwrap();
        assert_eq!(g.channels, 1);
        // The shipped metrics are the training command's output, and the
        // model they describe beats every baseline on PSNR and SSIM.
        #[cfg(feature = "train")]
        {
            let m: serde_json::Value = serde_json::from_str(BUILTIN_METRICS).unwrap();
            let table: crate::eval::EvalTable =
                serde_json::from_value(m["heldout"].clone()).unwrap();
            assert!(table.beats_all("model"), "{}", table.markdown());
        }
        let c: serde_json::Value = serde_json::from_str(BUILTIN_CONFIG).unwrap();
        assert!(c["train"]["steps"].as_u64().unwrap() > 0);
        assert_eq!(
            enh.model.contract().extra["trained_by"],
            serde_json::json!("skyloc train enhance")
        );
    }
}

//! Evaluation: PSNR and SSIM (skyloc-metrics) of identity, the baselines
//! and the model on held-out pairs; no-reference SNR and noise sigma
//! (Immerkaer) before/after.

use serde::{Deserialize, Serialize};
use skyloc_metrics::image::{noise_sigma, psnr, snr_db, ssim};

/// Default seed of the held-out degradations the evaluation (and training's
/// held-out check) uses.
pub const DEFAULT_EVAL_SEED: u64 = 7;

use crate::baseline::{ClaheParams, DEFAULT_GAMMA_TARGET, adaptive_gamma, clahe, fixed_gamma};
use crate::frame::Frame;
use crate::{Error, Result};

/// Data range of the metrics (frames are in `[0, 1]`).
const RANGE: f64 = 1.0;
/// PSNR cap for identical frames (keeps means finite).
const PSNR_CAP_DB: f64 = 100.0;

/// The scores of one method.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodScore {
    /// Method name.
    pub method: String,
    /// Mean PSNR over the frames, dB.
    pub psnr_db: f64,
    /// Mean SSIM (channel mean) over the frames.
    pub ssim: f64,
    /// Mean no-reference luminance SNR of the output, dB.
    pub snr_db: f64,
    /// Mean no-reference noise sigma of the output luminance (Immerkaer,
    /// [`skyloc_metrics::image::noise_sigma`]), in `[0, 1]` units.
    pub noise_sigma: f64,
    /// Mean luminance of the output.
    pub mean_luminance: f64,
}

/// A comparison table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalTable {
    /// What the pairs are.
    pub set: String,
    /// Number of pairs.
    pub frames: usize,
    /// One row per method: identity, gamma-adaptive, gamma-2.2, clahe, model.
    pub rows: Vec<MethodScore>,
}

impl EvalTable {
    /// The row of `method`.
    pub fn row(&self, method: &str) -> Option<&MethodScore> {
        self.rows.iter().find(|r| r.method == method)
    }

    /// True when `method` beats every other row on both PSNR and SSIM.
    pub fn beats_all(&self, method: &str) -> bool {
        let Some(m) = self.row(method) else {
            return false;
        };
        self.rows
            .iter()
            .filter(|r| r.method != method)
            .all(|r| m.psnr_db > r.psnr_db && m.ssim > r.ssim)
    }

    /// A Markdown table.
    pub fn markdown(&self) -> String {
        let mut s = format!(
            "{} ({} pairs)\n\n| method | PSNR dB | SSIM | SNR dB | noise sigma | mean Y |\n|---|---|---|---|---|---|\n",
            self.set, self.frames
        );
        for r in &self.rows {
            s.push_str(&format!(
                "| {} | {:.2} | {:.4} | {:.2} | {:.4} | {:.3} |\n",
                r.method, r.psnr_db, r.ssim, r.snr_db, r.noise_sigma, r.mean_luminance
            ));
        }
        s
    }
}

/// A named enhancement method.
pub type Method<'a> = (&'a str, &'a (dyn Fn(&Frame) -> Result<Frame> + Sync));

/// Scores `methods` on `(low, clean)` pairs.
pub fn evaluate(set: &str, pairs: &[(Frame, Frame)], methods: &[Method<'_>]) -> Result<EvalTable> {
    if pairs.is_empty() {
        return Err(Error::param("evaluate", "no pairs"));
    }
    let mut rows = Vec::new();
    for (name, f) in methods {
        let (mut p, mut s, mut n, mut z, mut y) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (low, clean) in pairs {
            let out = f(low)?;
            let (a, b) = (out.to_metrics()?, clean.to_metrics()?);
            p += psnr(&a, &b, RANGE)?.min(PSNR_CAP_DB);
            s += ssim(&a, &b, RANGE)?.channel_mean;
            n += snr_db(&a)?;
            z += noise_sigma(&a)?;
            y += f64::from(out.mean_luminance());
        }
        let k = pairs.len() as f64;
        rows.push(MethodScore {
            method: (*name).to_owned(),
            psnr_db: p / k,
            ssim: s / k,
            snr_db: n / k,
            noise_sigma: z / k,
            mean_luminance: y / k,
        });
    }
    Ok(EvalTable {
        set: set.to_owned(),
        frames: pairs.len(),
        rows,
    })
}

/// An image-to-image method under evaluation.
pub type FrameFn<'a> = dyn Fn(&Frame) -> Result<Frame> + Sync + 'a;

/// Identity, adaptive gamma, fixed gamma and CLAHE, plus `model` when given.
pub fn evaluate_with_baselines(
    set: &str,
    pairs: &[(Frame, Frame)],
    model: Option<&FrameFn<'_>>,
) -> Result<EvalTable> {
    let identity = |f: &Frame| Ok(f.clone());
    let gamma = |f: &Frame| adaptive_gamma(f, DEFAULT_GAMMA_TARGET);
    let gamma22 = |f: &Frame| Ok(fixed_gamma(f));
    let cl = |f: &Frame| clahe(f, &ClaheParams::default());
    let mut methods: Vec<Method<'_>> = vec![
        ("identity", &identity),
        ("gamma-adaptive", &gamma),
        ("gamma-2.2", &gamma22),
        ("clahe", &cl),
    ];
    if let Some(m) = model {
        methods.push(("model", m));
    }
    evaluate(set, pairs, &methods)
}

/// Seed of the Brighton darkening.
const BRIGHTON_SEED: u64 = 11;
/// Largest Brighton photo side used (photos are downscaled to it).
const BRIGHTON_MAX_SIDE: u32 = 512;

/// The real Brighton drone photos (`<SKYLOC_SHARED_DATA>/brighton/images`)
/// darkened by [`skyloc_sim::degrade::low_light`] with the night preset:
/// `(dark, original)` pairs. There are no real night photos in the shared
/// data; this is real content with synthetic darkness. Empty when absent.
pub fn brighton_pairs() -> Result<Vec<(Frame, Frame)>> {
    let Some(dir) = skyloc_core::testing::shared_data("brighton/images") else {
        return Ok(Vec::new());
    };
    let mut files: Vec<std::path::PathBuf> = std::fs::read_dir(&dir)
        .map_err(|source| Error::Io {
            path: dir.clone(),
            source,
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| skyloc_core::fsutil::extension_lower(p) == "jpg")
        .collect();
    files.sort();
    let mut out = Vec::new();
    for (i, f) in files.iter().enumerate() {
        let img = image::open(f).map_err(|e| Error::image(f, e.to_string()))?;
        let img = img
            .thumbnail(BRIGHTON_MAX_SIDE, BRIGHTON_MAX_SIDE)
            .to_rgb8();
        let (w, h) = (img.width() as usize, img.height() as usize);
        let clean = Frame::from_u8(w, h, 3, img.as_raw())?;
        let r = skyloc_core::raster::Raster::new(w, h, 3, img.into_raw())?;
        let dark = skyloc_sim::degrade::low_light(
            &r,
            &skyloc_sim::degrade::LowLightParams::night(),
            BRIGHTON_SEED + i as u64,
        )?;
        out.push((Frame::from_u8(w, h, 3, &dark.data)?, clean));
    }
    Ok(out)
}

/// The full evaluation of an enhancer: the held-out procedural scene
/// (rendered into / read from `cache`, default [`DataParams`]) and the
/// darkened Brighton photos (when the shared data is there). The model runs
/// with the gate disabled (every frame enhanced).
pub fn evaluate_enhancer(enh: &crate::Enhancer, cache: &std::path::Path) -> Result<Vec<EvalTable>> {
    let p = crate::data::DataParams::default();
    let set = crate::data::PairedSet::load_or_render(&p, cache)?;
    let params = crate::EnhanceParams {
        gate_luminance: 1.0,
        ..enh.params.clone()
    };
    let multiple = crate::model::required_multiple(enh.model.contract());
    let run = |t: &skyloc_nn::Tensor| -> Result<skyloc_nn::Tensor> {
        Ok(enh.model.run(std::slice::from_ref(t))?.swap_remove(0))
    };
    let model = |f: &Frame| Ok(crate::enhance::enhance_with(&run, multiple, f, &params)?.0);
    let mut tables = vec![evaluate_with_baselines(
        &format!("held-out procedural scene {}", p.heldout_seed),
        &set.heldout_pairs(DEFAULT_EVAL_SEED)?,
        Some(&model),
    )?];
    let b = brighton_pairs()?;
    if !b.is_empty() {
        tables.push(evaluate_with_baselines(
            "Brighton drone photos darkened by low_light (night preset)",
            &b,
            Some(&model),
        )?);
    }
    Ok(tables)
}

#[cfg(test)]
mod tests {
    use super::*;
    use skyloc_nn::rng::SplitMix64;

    #[test]
    fn an_oracle_beats_the_baselines_and_identity_scores_as_computed() {
        let mut rng = SplitMix64::new(2);
        let mut pairs = Vec::new();
        for _ in 0..2 {
            let clean: Vec<f32> = (0..3 * 24 * 20)
                .map(|_| 0.2 + 0.6 * rng.uniform() as f32)
                .collect();
            let clean = Frame::new(24, 20, 3, clean).unwrap();
            let low = Frame {
                data: clean.data.iter().map(|v| v * 0.2).collect(),
                ..clean.clone()
            };
            pairs.push((low, clean));
        }
        let oracle = |f: &Frame| {
            Ok(Frame {
                data: f.data.iter().map(|v| (v * 5.0).min(1.0)).collect(),
                ..f.clone()
            })
        };
        let t = evaluate_with_baselines("t", &pairs, Some(&oracle)).unwrap();
        assert_eq!(t.rows.len(), 5);
        assert!(t.beats_all("model"), "{}", t.markdown());
        // Identity PSNR by hand: MSE of 0.8 * clean.
        let mut want = 0.0;
        for (lo, cl) in &pairs {
            let mse: f64 = lo
                .data
                .iter()
                .zip(&cl.data)
                .map(|(a, b)| f64::from(a - b).powi(2))
                .sum::<f64>()
                / lo.data.len() as f64;
            want += 10.0 * (1.0 / mse).log10();
        }
        want /= pairs.len() as f64;
        assert!((t.row("identity").unwrap().psnr_db - want).abs() < 1e-3);
        assert!(evaluate("x", &[], &[]).is_err());
    }
}

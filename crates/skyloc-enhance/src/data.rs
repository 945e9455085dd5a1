//! Paired synthetic low-light data from skyloc-sim.
//!
//! Well-lit views are rendered from procedural scenes
//! ([`skyloc_sim::procedural`], [`skyloc_sim::trajectory::random_views`],
//! [`skyloc_sim::render::render`]); the training scenes' seeds differ from
//! the held-out scene's (cross-area evaluation). The clean frames are cached
//! as PNG under `<run_dir>/data/` so a resumed or repeated run does not
//! re-render. Low-light versions are made on the fly by [`degrade`]:
//! mostly [`skyloc_sim::degrade::low_light`] with parameters randomised
//! between the evening / night / dark-night presets, sometimes the seed's
//! plain "gamma + noise" transform.

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use skyloc_core::camera::Intrinsics;
use skyloc_core::raster::Raster;
use skyloc_nn::rng::SplitMix64;
use skyloc_sim::degrade::{LowLightParams, low_light};
use skyloc_sim::procedural::{ProceduralParams, ProceduralScene};
use skyloc_sim::render::{RenderParams, render};
use skyloc_sim::trajectory::{RandomViewParams, random_views};

use crate::frame::{BitDepth, Frame, read_image, write_image};
use crate::{Error, Result};

/// Exposure range of the randomised sensor model (log-uniform).
pub const EXPOSURE_RANGE: [f64; 2] = [0.01, 0.3];
/// Full-well range, electrons (log-uniform).
pub const FULL_WELL_RANGE: [f64; 2] = [800.0, 2500.0];
/// Read-noise range, electrons (uniform).
pub const READ_NOISE_RANGE: [f64; 2] = [2.0, 6.0];
/// Digital-gain range (log-uniform).
pub const GAIN_RANGE: [f64; 2] = [1.0, 8.0];
/// Upper bound of `exposure * gain` (the output stays a low-light image).
pub const MAX_EXPOSURE_GAIN: f64 = 0.5;
/// Per-channel colour-cast multipliers (uniform).
pub const CAST_RANGE: [f64; 2] = [0.8, 1.1];
/// Share of samples made with the seed's plain gamma + noise transform.
pub const PLAIN_SHARE: f64 = 0.2;
/// Gamma range of the plain transform (`out = k * in^gamma + noise`).
pub const PLAIN_GAMMA_RANGE: [f64; 2] = [2.0, 4.0];
/// Brightness factor range `k` of the plain transform.
pub const PLAIN_SCALE_RANGE: [f64; 2] = [0.4, 1.0];
/// Gaussian noise sigma range of the plain transform.
pub const PLAIN_NOISE_RANGE: [f64; 2] = [0.005, 0.03];
/// Seed offset of the held-out degradations.
const HELDOUT_SEED_TAG: u64 = 0xE7A1_0000;

/// What to render.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DataParams {
    /// Procedural scene seeds of the training set.
    pub train_seeds: Vec<u64>,
    /// Procedural scene seed of the held-out set (not in `train_seeds`).
    pub heldout_seed: u64,
    /// Planned views per training scene.
    pub frames_per_scene: usize,
    /// Planned views of the held-out scene.
    pub heldout_frames: usize,
    /// Frame width, pixels.
    pub width: u32,
    /// Frame height, pixels.
    pub height: u32,
    /// Horizontal field of view, degrees.
    pub hfov_deg: f64,
    /// Scene side, metres.
    pub scene_size_m: f64,
    /// Scene ground sample distance, metres.
    pub scene_gsd: f64,
    /// Camera altitude range above ground, metres.
    pub altitude_agl_range: [f64; 2],
    /// Largest off-nadir pitch, degrees.
    pub pitch_max_deg: f64,
}

impl Default for DataParams {
    fn default() -> Self {
        Self {
            train_seeds: vec![101, 102, 103, 104],
            heldout_seed: 900,
            frames_per_scene: 40,
            heldout_frames: 16,
            width: 256,
            height: 192,
            hfov_deg: 60.0,
            scene_size_m: 1000.0,
            scene_gsd: 1.0,
            altitude_agl_range: [80.0, 250.0],
            pitch_max_deg: 10.0,
        }
    }
}

impl DataParams {
    /// Errors on overlapping seeds or empty sets.
    pub fn validate(&self) -> Result<()> {
        if self.train_seeds.is_empty() || self.frames_per_scene == 0 || self.heldout_frames == 0 {
            return Err(Error::param("data", "empty training or held-out set"));
        }
        if self.train_seeds.contains(&self.heldout_seed) {
            return Err(Error::param(
                "data.heldout_seed",
                format!("{} is also a training scene", self.heldout_seed),
            ));
        }
        Ok(())
    }
}

/// Renders (or reads from the cache) the clean views of one scene.
fn scene_frames(p: &DataParams, seed: u64, n: usize, dir: &Path) -> Result<Vec<Frame>> {
    let done = dir.join("done");
    if done.exists() {
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(|source| Error::Io {
                path: dir.to_path_buf(),
                source,
            })?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "png"))
            .collect();
        files.sort();
        return files.iter().map(|f| Ok(read_image(f)?.0)).collect();
    }
    std::fs::create_dir_all(dir).map_err(|source| Error::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let scene = ProceduralScene::new(ProceduralParams {
        seed,
        size_m: [p.scene_size_m; 2],
        gsd: p.scene_gsd,
        ..ProceduralParams::default()
    })?;
    let k = Intrinsics::from_fov(p.width, p.height, p.hfov_deg)?;
    let traj = random_views(
        &scene,
        &k,
        &RandomViewParams {
            n_frames: n,
            altitude_agl_range: p.altitude_agl_range,
            pitch_max_deg: p.pitch_max_deg,
            seed,
            ..RandomViewParams::default()
        },
    )?;
    let frames: Vec<Option<Frame>> = traj
        .frames
        .par_iter()
        .map(|f| -> Result<Option<Frame>> {
            match render(&scene, &f.pose, &k, &RenderParams::default()) {
                Ok(out) => Ok(Some(Frame::from_u8(
                    out.rgb.width,
                    out.rgb.height,
                    3,
                    &out.rgb.data,
                )?)),
                // A view that misses the map is skipped, as flight writers do.
                Err(skyloc_sim::Error::Frame { .. }) => Ok(None),
                Err(e) => Err(e.into()),
            }
        })
        .collect::<Result<_>>()?;
    let frames: Vec<Frame> = frames.into_iter().flatten().collect();
    for (i, f) in frames.iter().enumerate() {
        write_image(&dir.join(format!("{i:04}.png")), f, BitDepth::Eight)?;
    }
    skyloc_core::fsutil::write_bytes_atomic(&done, b"ok\n")?;
    Ok(frames)
}

/// The clean training and held-out frames (rendered once, then cached
/// under `cache_dir`).
#[derive(Debug, Clone)]
pub struct PairedSet {
    /// Training frames (all training scenes).
    pub train: Vec<Frame>,
    /// Held-out frames (the held-out scene).
    pub heldout: Vec<Frame>,
}

impl PairedSet {
    /// Renders or loads the set.
    pub fn load_or_render(p: &DataParams, cache_dir: &Path) -> Result<Self> {
        p.validate()?;
        let mut train = Vec::new();
        for &s in &p.train_seeds {
            train.extend(scene_frames(
                p,
                s,
                p.frames_per_scene,
                &cache_dir.join(format!("scene_{s}")),
            )?);
        }
        let heldout = scene_frames(
            p,
            p.heldout_seed,
            p.heldout_frames,
            &cache_dir.join(format!("heldout_{}", p.heldout_seed)),
        )?;
        if train.is_empty() || heldout.is_empty() {
            return Err(Error::param("data", "no frame could be rendered"));
        }
        Ok(Self { train, heldout })
    }

    /// The held-out pairs `(low light, clean)`, degraded deterministically.
    pub fn heldout_pairs(&self, seed: u64) -> Result<Vec<(Frame, Frame)>> {
        self.heldout
            .iter()
            .enumerate()
            .map(|(i, f)| {
                let mut rng = SplitMix64::stream(seed ^ HELDOUT_SEED_TAG, i as u64);
                Ok((degrade(f, &mut rng)?, f.clone()))
            })
            .collect()
    }
}

fn log_uniform(rng: &mut SplitMix64, r: [f64; 2]) -> f64 {
    (r[0].ln() + rng.uniform() * (r[1].ln() - r[0].ln())).exp()
}

fn uniform(rng: &mut SplitMix64, r: [f64; 2]) -> f64 {
    r[0] + rng.uniform() * (r[1] - r[0])
}

/// Randomised sensor parameters between the evening, night and dark-night presets.
pub fn random_low_light(rng: &mut SplitMix64) -> LowLightParams {
    let exposure = log_uniform(rng, EXPOSURE_RANGE);
    let gain = log_uniform(rng, GAIN_RANGE).min(MAX_EXPOSURE_GAIN / exposure);
    LowLightParams {
        exposure,
        full_well_e: log_uniform(rng, FULL_WELL_RANGE),
        read_noise_e: uniform(rng, READ_NOISE_RANGE),
        gain,
        colour_cast: Some([
            uniform(rng, CAST_RANGE),
            uniform(rng, CAST_RANGE),
            uniform(rng, CAST_RANGE),
        ]),
        output_gamma: None,
    }
}

/// A low-light version of a clean RGB frame: the randomised sensor model
/// (share `1 - PLAIN_SHARE`) or the plain gamma + Gaussian noise transform;
/// 8-bit quantised either way.
pub fn degrade(clean: &Frame, rng: &mut SplitMix64) -> Result<Frame> {
    if clean.channels != 3 {
        return Err(Error::param("degrade", "an RGB frame is needed"));
    }
    let seed = rng.next_u64();
    if rng.uniform() < PLAIN_SHARE {
        let g = uniform(rng, PLAIN_GAMMA_RANGE) as f32;
        let k = uniform(rng, PLAIN_SCALE_RANGE) as f32;
        let s = uniform(rng, PLAIN_NOISE_RANGE);
        let mut noise = SplitMix64::new(seed);
        let data = clean
            .data
            .iter()
            .map(|&v| {
                let x = k * v.powf(g) + (s * noise.normal()) as f32;
                (x.clamp(0.0, 1.0) * 255.0).round() / 255.0
            })
            .collect();
        return Frame::new(clean.width, clean.height, 3, data);
    }
    let p = random_low_light(rng);
    let r = Raster::new(clean.width, clean.height, 3, clean.to_u8())?;
    let out = low_light(&r, &p, seed)?;
    Frame::from_u8(out.width, out.height, 3, &out.data)
}

/// A training batch: `(low light, clean)` as planar `[n, 3, size, size]`
/// data, random crops and flips of random training frames.
pub fn sample_batch(
    frames: &[Frame],
    n: usize,
    size: usize,
    rng: &mut SplitMix64,
) -> Result<(Vec<f32>, Vec<f32>)> {
    let mut low = Vec::with_capacity(n * 3 * size * size);
    let mut clean = Vec::with_capacity(n * 3 * size * size);
    for _ in 0..n {
        let f = &frames[rng.below(frames.len())];
        if f.width < size || f.height < size {
            return Err(Error::param(
                "crop",
                format!("{size} is larger than a {} x {} frame", f.width, f.height),
            ));
        }
        let x = rng.below(f.width - size + 1);
        let y = rng.below(f.height - size + 1);
        let crop = f.crop(x, y, size, size)?;
        let (fx, fy) = (rng.uniform() < 0.5, rng.uniform() < 0.5);
        let d = degrade(&crop, rng)?;
        for (src, dst) in [(&d, &mut low), (&crop, &mut clean)] {
            for c in 0..3 {
                for r in 0..size {
                    let sr = if fy { size - 1 - r } else { r };
                    for col in 0..size {
                        let sc = if fx { size - 1 - col } else { col };
                        dst.push(src.data[(sr * size + sc) * 3 + c]);
                    }
                }
            }
        }
    }
    Ok((low, clean))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn degradation_darkens_deterministically() {
        let mut rng = SplitMix64::new(5);
        let data: Vec<f32> = (0..3 * 32 * 24)
            .map(|_| 0.3 + 0.5 * rng.uniform() as f32)
            .collect();
        let f = Frame::new(32, 24, 3, data).unwrap();
        let mut darker = 0;
        for s in 0..20 {
            let a = degrade(&f, &mut SplitMix64::new(s)).unwrap();
            let b = degrade(&f, &mut SplitMix64::new(s)).unwrap();
            assert_eq!(a, b);
            if a.mean_luminance() < f.mean_luminance() {
                darker += 1;
            }
        }
        assert!(darker >= 18, "{darker} of 20 darker");
        let (lo, cl) = sample_batch(&[f], 2, 16, &mut SplitMix64::new(1)).unwrap();
        assert_eq!(lo.len(), 2 * 3 * 16 * 16);
        assert_eq!(cl.len(), lo.len());
        let p = DataParams {
            heldout_seed: 101,
            ..DataParams::default()
        };
        assert!(p.validate().is_err());
    }

    #[test]
    fn a_tiny_set_renders_and_is_cached() {
        let dir = tempfile::tempdir().unwrap();
        let p = DataParams {
            train_seeds: vec![1],
            heldout_seed: 2,
            frames_per_scene: 2,
            heldout_frames: 1,
            width: 32,
            height: 24,
            scene_size_m: 500.0,
            scene_gsd: 1.0,
            // Low enough that the footprint margin leaves room in 500 m.
            altitude_agl_range: [40.0, 80.0],
            ..DataParams::default()
        };
        let a = PairedSet::load_or_render(&p, dir.path()).unwrap();
        assert!(!a.train.is_empty() && !a.heldout.is_empty());
        let b = PairedSet::load_or_render(&p, dir.path()).unwrap();
        assert_eq!(a.train, b.train);
        assert!(dir.path().join("scene_1/done").exists());
        let pairs = a.heldout_pairs(3).unwrap();
        assert_eq!(pairs, a.heldout_pairs(3).unwrap());
    }
}

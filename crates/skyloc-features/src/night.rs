//! Low-light drone frames for training and evaluation.
//!
//! A render is made from the full-resolution image file (before the resize
//! to the network input, so the sensor noise is downsampled the way a real
//! night capture is): the skyloc-sim sensor model
//! ([`skyloc_sim::degrade::low_light`]) with either randomised parameters
//! between the evening and the dark-night presets
//! ([`skyloc_enhance::data::random_low_light`], what the enhancer is trained
//! on) or one fixed preset (the flights' `night` variant uses
//! [`LowLightParams::night`]), optionally passed through a low-light
//! enhancer, then preprocessed like every other input
//! ([`crate::retrieve::preprocess`]).
//!
//! Renders are seeded per (image, render) index, so a stack is the same on
//! any thread count.

use std::path::PathBuf;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use skyloc_enhance::Enhancer;
use skyloc_enhance::frame::Frame;
use skyloc_nn::Normalisation;
use skyloc_nn::rng::SplitMix64;
use skyloc_sim::degrade::{LowLightParams, low_light};

use crate::data::ImageStack;
use crate::retrieve::{RgbImage, preprocess};
use crate::{Error, Result};

/// Bands of an RGB image.
const RGB: usize = 3;
/// Default low-light renders per training frame.
pub const DEFAULT_RENDERS: usize = 2;

/// Low-light training frames: with probability `probability` a training
/// drone frame is replaced by one of its `renders` low-light renders
/// (randomised sensor parameters), of which the share `enhanced_share` went
/// through the shipped enhancer first. `probability = 0` (the default)
/// trains on day frames only and draws no extra random numbers, so such a
/// run reproduces a run made before this option existed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct NightAugment {
    /// Probability that a training frame is replaced by a low-light render.
    pub probability: f64,
    /// Of the replaced frames, the share that is enhanced first.
    pub enhanced_share: f64,
    /// Low-light renders per training frame (each with its own sensor
    /// parameters and noise).
    pub renders: usize,
    /// Seed of the sensor parameters and the noise.
    pub seed: u64,
}

impl Default for NightAugment {
    fn default() -> Self {
        Self {
            probability: 0.0,
            enhanced_share: 0.0,
            renders: DEFAULT_RENDERS,
            seed: 0,
        }
    }
}

impl NightAugment {
    /// Whether any training frame is replaced.
    pub fn active(&self) -> bool {
        self.probability > 0.0
    }

    /// Errors unless the probabilities are in `[0, 1]` and, when active,
    /// `renders >= 1`.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("night.probability", self.probability),
            ("night.enhanced_share", self.enhanced_share),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(Error::Param {
                    name,
                    reason: format!("{v} is not in [0, 1]"),
                });
            }
        }
        if self.active() && self.renders == 0 {
            return Err(Error::Param {
                name: "night.renders",
                reason: "at least one render per frame is needed".into(),
            });
        }
        Ok(())
    }
}

/// The sensor parameters of a render.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sensor {
    /// Randomised between the evening and the dark-night presets, per render.
    Random,
    /// One preset for every render (only the noise differs).
    Preset(LowLightParams),
}

/// `renders` low-light renders of each image file in `paths`, preprocessed
/// to `size` with `norm`: render `r` of image `i` is image
/// `i * renders + r` of the stack. With `enhancer`, every render goes
/// through it before preprocessing.
pub fn night_stack(
    paths: &[PathBuf],
    size: usize,
    norm: &Normalisation,
    renders: usize,
    seed: u64,
    sensor: Sensor,
    enhancer: Option<&Enhancer>,
) -> Result<ImageStack> {
    let jobs: Vec<(usize, usize)> = (0..paths.len())
        .flat_map(|i| (0..renders).map(move |r| (i, r)))
        .collect();
    let parts: Vec<Vec<f32>> = jobs
        .par_iter()
        .map(|&(i, r)| {
            let path = &paths[i];
            let bad = |e: &dyn std::fmt::Display| Error::image(path, e.to_string());
            let img = skyloc_io::raster::read_u8(path)?;
            if img.bands != RGB {
                return Err(Error::image(
                    path,
                    format!("{} bands; an RGB image is needed", img.bands),
                ));
            }
            let mut rng = SplitMix64::stream(seed, (i * renders + r) as u64);
            let params = match sensor {
                Sensor::Random => skyloc_enhance::data::random_low_light(&mut rng),
                Sensor::Preset(p) => p,
            };
            let dark = low_light(&img, &params, rng.next_u64()).map_err(|e| bad(&e))?;
            let (w, h) = (dark.width, dark.height);
            let bytes = match enhancer {
                Some(enh) => {
                    let frame = Frame::from_u8(w, h, RGB, &dark.data).map_err(|e| bad(&e))?;
                    enh.enhance(&frame).map_err(|e| bad(&e))?.0.to_u8()
                }
                None => dark.data,
            };
            let t = preprocess(
                &RgbImage {
                    width: w,
                    height: h,
                    data: &bytes,
                },
                size,
                norm,
            )?;
            Ok(t.data)
        })
        .collect::<Result<_>>()?;
    Ok(ImageStack {
        size,
        len: parts.len(),
        data: parts.concat(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_png(dir: &std::path::Path, name: &str, seed: u64) -> PathBuf {
        let (w, h) = (40u32, 32u32);
        let mut rng = SplitMix64::new(seed);
        let img = image::RgbImage::from_fn(w, h, |x, y| {
            let v = (x * 5 + y * 3) as u8;
            image::Rgb([v, v.wrapping_add(rng.below(40) as u8), 200 - v / 2])
        });
        let p = dir.join(name);
        img.save(&p).unwrap();
        p
    }

    fn norm() -> Normalisation {
        crate::model::EffiVggParams::default().contract().inputs[0]
            .normalisation
            .clone()
            .unwrap()
    }

    #[test]
    fn renders_are_darker_seeded_and_in_order() {
        let dir = tempfile::tempdir().unwrap();
        let paths = vec![
            write_png(dir.path(), "a.png", 1),
            write_png(dir.path(), "b.png", 2),
        ];
        let n = norm();
        let day = crate::data::load_stack(&paths, 32, &n).unwrap();
        let night = night_stack(&paths, 32, &n, 2, 7, Sensor::Random, None).unwrap();
        assert_eq!(night.len, 4);
        assert_eq!(night.size, 32);
        // Raw brightness (undo the normalisation) drops for every render.
        let raw_mean = |img: &[f32]| {
            let s = 32 * 32;
            (0..3)
                .map(|c| {
                    img[c * s..(c + 1) * s]
                        .iter()
                        .map(|v| v * n.std[c] + n.mean[c])
                        .sum::<f32>()
                })
                .sum::<f32>()
                / (3 * s) as f32
        };
        for k in 0..4 {
            assert!(raw_mean(night.image(k)) < 0.6 * raw_mean(day.image(k / 2)));
        }
        // The two renders of one image differ; the same seed repeats them
        // exactly, another seed does not.
        assert_ne!(night.image(0), night.image(1));
        let again = night_stack(&paths, 32, &n, 2, 7, Sensor::Random, None).unwrap();
        assert_eq!(again, night);
        let other = night_stack(&paths, 32, &n, 2, 8, Sensor::Random, None).unwrap();
        assert_ne!(other, night);
        // A fixed preset is used as given.
        let preset = night_stack(
            &paths,
            32,
            &n,
            1,
            7,
            Sensor::Preset(LowLightParams::evening()),
            None,
        )
        .unwrap();
        assert_eq!(preset.len, 2);
    }

    #[test]
    fn bad_files_and_parameters_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("missing.png");
        let e = night_stack(&[missing], 32, &norm(), 1, 0, Sensor::Random, None).unwrap_err();
        assert!(e.to_string().contains("missing.png"), "{e}");
        let bad = NightAugment {
            probability: 1.5,
            ..NightAugment::default()
        };
        assert!(bad.validate().is_err());
        let none = NightAugment {
            probability: 0.5,
            renders: 0,
            ..NightAugment::default()
        };
        assert!(none.validate().is_err());
        assert!(NightAugment::default().validate().is_ok());
        assert!(!NightAugment::default().active());
    }
}

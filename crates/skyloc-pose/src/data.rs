//! Pose samples from flight folders (`docs/FLIGHT_FORMAT.md`), image
//! preprocessing for the pose model, and the training augmentations.
//!
//! Frames: poses are world-to-camera (`x_cam = R x_world + t`), world =
//! the flight's map frame (x east, y north, z up, metres), camera x right,
//! y down, z forward.

use std::path::{Path, PathBuf};

use skyloc_core::pose::{Pose, Quat};
use skyloc_io::flight::Flight;
use skyloc_nn::Normalisation;
use skyloc_nn::rng::SplitMix64;

use crate::{Error, Result};

/// The world-to-camera rotation of a nadir camera with image up = north:
/// camera x = east, y = south, z = down (180 degrees about x).
pub const NADIR_NORTH_UP: [f64; 4] = [0.0, 1.0, 0.0, 0.0];

/// The input normalisation a retrieval model's contract declares.
pub(crate) fn input_norm(m: &skyloc_nn::infer::Model) -> Result<Normalisation> {
    m.contract()
        .input_normalisation()
        .cloned()
        .ok_or_else(|| Error::param("features", "the model's input has no normalisation"))
}

/// RGB channels.
const RGB: usize = 3;
/// 8-bit channel maximum.
const U8_MAX: f32 = 255.0;
/// The rotation of the camera by 180 degrees about its optical axis,
/// `(w, x, y, z)`: the pose of an image turned upside down.
const HALF_TURN_Z: [f64; 4] = [0.0, 0.0, 0.0, 1.0];

/// One frame of a flight with its ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseSample {
    /// Frame name.
    pub name: String,
    /// The (daylight) image.
    pub image: PathBuf,
    /// Other renderings of the same view by kind (`night`, ...).
    pub variants: Vec<(String, PathBuf)>,
    /// Ground-truth world-to-camera pose.
    pub pose: Pose,
    /// Depth image (float32 z-depth, metres), when the flight has one.
    pub depth: Option<PathBuf>,
    /// The noisy GNSS/IMU prior pose, when the flight has one.
    pub prior: Option<Pose>,
}

/// The frames of the flight folder `folder` that have a ground-truth pose,
/// in capture order, with the flight manifest.
pub fn load_flight(folder: &Path) -> Result<(Flight, Vec<PoseSample>)> {
    let flight = Flight::read(folder)?;
    let mut out = Vec::with_capacity(flight.frames.len());
    for f in &flight.frames {
        let pose = f.pose()?;
        out.push(PoseSample {
            name: f.name.clone(),
            image: Flight::resolve(folder, &f.image),
            variants: f
                .variants
                .iter()
                .map(|(k, v)| (k.clone(), Flight::resolve(folder, v)))
                .collect(),
            pose,
            depth: f.depth.as_ref().map(|d| Flight::resolve(folder, d)),
            prior: f.prior.as_ref().map(|p| p.pose()).transpose()?,
        });
    }
    if out.is_empty() {
        return Err(Error::input(
            folder.join("flight.json"),
            "the flight has no frames",
        ));
    }
    Ok((flight, out))
}

/// An RGB8 image, row-major, interleaved.
#[derive(Debug, Clone, PartialEq)]
pub struct Rgb {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// `width * height * 3` bytes.
    pub data: Vec<u8>,
}

/// Reads an image file as RGB8.
pub fn read_rgb(path: &Path) -> Result<Rgb> {
    let img = image::open(path)
        .map_err(|e| Error::input(path, format!("cannot decode the image: {e}")))?
        .to_rgb8();
    let (w, h) = (img.width() as usize, img.height() as usize);
    if w == 0 || h == 0 {
        return Err(Error::input(path, "empty image"));
    }
    Ok(Rgb {
        width: w,
        height: h,
        data: img.into_raw(),
    })
}

/// Area weights of a 1-D resampling from `src` to `dst` samples over the
/// source interval `[lo, lo + len)`: for each output sample, the source
/// indices it covers with their overlap (summing to 1).
fn area_weights(src: usize, lo: f64, len: f64, dst: usize) -> Vec<Vec<(usize, f32)>> {
    let step = len / dst as f64;
    (0..dst)
        .map(|o| {
            let a = lo + o as f64 * step;
            let b = a + step;
            let mut w = Vec::new();
            let first = a.floor().max(0.0) as usize;
            let last = (b.ceil() as usize).min(src);
            for i in first..last {
                let ov = (b.min(i as f64 + 1.0) - a.max(i as f64)).max(0.0);
                if ov > 0.0 {
                    w.push((i, (ov / step) as f32));
                }
            }
            if w.is_empty() {
                w.push((first.min(src - 1), 1.0));
            }
            w
        })
        .collect()
}

/// The model input `[3, height, width]` (CHW, f32) of `img`: the largest
/// centred crop with the output's aspect ratio, area-averaged down (or
/// box-sampled up) to `width x height`, bytes scaled to [0, 1], then
/// `norm`. Area averaging makes the input the same whether a frame was
/// rendered at 256 x 192 or 512 x 384.
pub fn preprocess(
    img: &Rgb,
    width: usize,
    height: usize,
    norm: &Normalisation,
) -> Result<Vec<f32>> {
    if width == 0 || height == 0 {
        return Err(Error::param("input size", "must be positive"));
    }
    if img.data.len() != img.width * img.height * RGB {
        return Err(Error::param(
            "image",
            format!(
                "{}x{} RGB needs {} bytes, got {}",
                img.width,
                img.height,
                img.width * img.height * RGB,
                img.data.len()
            ),
        ));
    }
    if norm.mean.len() != RGB || norm.std.len() != RGB || norm.std.contains(&0.0) {
        return Err(Error::param("normalisation", format!("{norm:?}")));
    }
    let want = width as f64 / height as f64;
    let (sw, sh) = (img.width as f64, img.height as f64);
    let (cw, ch) = if sw / sh > want {
        (sh * want, sh)
    } else {
        (sw, sw / want)
    };
    let wx = area_weights(img.width, (sw - cw) / 2.0, cw, width);
    let wy = area_weights(img.height, (sh - ch) / 2.0, ch, height);
    let mut out = vec![0.0f32; RGB * width * height];
    let plane = width * height;
    for (oy, ry) in wy.iter().enumerate() {
        for (ox, rx) in wx.iter().enumerate() {
            let mut acc = [0.0f32; RGB];
            for &(y, fy) in ry {
                let row = y * img.width;
                for &(x, fx) in rx {
                    let p = (row + x) * RGB;
                    for (c, a) in acc.iter_mut().enumerate() {
                        *a += f32::from(img.data[p + c]) * fx * fy;
                    }
                }
            }
            for c in 0..RGB {
                let v = acc[c] / U8_MAX;
                out[c * plane + oy * width + ox] = (v * norm.scale - norm.mean[c]) / norm.std[c];
            }
        }
    }
    Ok(out)
}

/// Turns a preprocessed `[3, h, w]` image upside down (180 degrees).
pub fn rotate_half_turn(chw: &mut [f32], width: usize, height: usize) {
    for plane in chw.chunks_mut(width * height) {
        plane.reverse();
    }
}

/// The pose of the camera turned by 180 degrees about its optical axis
/// (centre unchanged): exact for [`rotate_half_turn`] when the principal
/// point is the image centre, as in simulated frames.
pub fn half_turn_pose(p: &Pose) -> Result<Pose> {
    let [w, x, y, z] = HALF_TURN_Z;
    let d = Quat::new(w, x, y, z)?;
    Ok(Pose::from_rotation_and_center(
        d.multiply(&p.rotation),
        p.camera_center(),
    ))
}

/// Photometric augmentation drawn per training sample (spec: brightness,
/// contrast, noise, blur), applied to the 8-bit image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Photometric {
    /// Brightness factor.
    pub brightness: f32,
    /// Contrast factor about the mean.
    pub contrast: f32,
    /// Gamma.
    pub gamma: f32,
    /// Gaussian noise sigma (of [0, 1] values).
    pub noise: f32,
    /// Box-blur radius, pixels (0: none).
    pub blur: usize,
}

/// Ranges of [`Photometric::draw`].
const BRIGHTNESS: [f32; 2] = [0.6, 1.4];
const CONTRAST: [f32; 2] = [0.7, 1.3];
const GAMMA: [f32; 2] = [0.7, 1.5];
const NOISE: [f32; 2] = [0.0, 0.04];
const BLUR_MAX: usize = 2;

impl Photometric {
    /// A random augmentation.
    pub fn draw(rng: &mut SplitMix64) -> Self {
        let u = |rng: &mut SplitMix64, r: [f32; 2]| r[0] + rng.uniform() as f32 * (r[1] - r[0]);
        Self {
            brightness: u(rng, BRIGHTNESS),
            contrast: u(rng, CONTRAST),
            gamma: u(rng, GAMMA),
            noise: u(rng, NOISE),
            blur: (rng.next_u64() % (BLUR_MAX as u64 + 1)) as usize,
        }
    }

    /// Applies the augmentation (`seed` draws the noise).
    pub fn apply(&self, img: &Rgb, seed: u64) -> Rgb {
        let mut rng = SplitMix64::new(seed);
        let n = img.data.len() as f32;
        let mean = img.data.iter().map(|&v| f32::from(v)).sum::<f32>() / n.max(1.0) / U8_MAX;
        let mut v: Vec<f32> = img
            .data
            .iter()
            .map(|&b| {
                let x = f32::from(b) / U8_MAX;
                let x = ((x - mean) * self.contrast + mean) * self.brightness;
                x.clamp(0.0, 1.0).powf(self.gamma) + self.noise * rng.normal() as f32
            })
            .collect();
        if self.blur > 0 {
            v = box_blur(&v, img.width, img.height, self.blur);
        }
        Rgb {
            width: img.width,
            height: img.height,
            data: v
                .iter()
                .map(|x| (x.clamp(0.0, 1.0) * U8_MAX).round() as u8)
                .collect(),
        }
    }
}

/// Separable box blur of an interleaved RGB float image (edges clamped).
fn box_blur(v: &[f32], w: usize, h: usize, r: usize) -> Vec<f32> {
    let rows = blur_pass(v, w, h, r, true);
    blur_pass(&rows, w, h, r, false)
}

/// One box-blur pass along x (`horizontal`) or y, edges clamped.
fn blur_pass(v: &[f32], w: usize, h: usize, r: usize, horizontal: bool) -> Vec<f32> {
    let k = (2 * r + 1) as f32;
    let mut out = vec![0.0f32; v.len()];
    for y in 0..h {
        for x in 0..w {
            for c in 0..RGB {
                let mut s = 0.0;
                for d in 0..=2 * r {
                    let (xx, yy) = if horizontal {
                        ((x + d).saturating_sub(r).min(w - 1), y)
                    } else {
                        (x, (y + d).saturating_sub(r).min(h - 1))
                    };
                    s += v[(yy * w + xx) * RGB + c];
                }
                out[(y * w + x) * RGB + c] = s / k;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit() -> Normalisation {
        Normalisation::unit(3)
    }

    #[test]
    fn area_resize_is_scale_consistent_and_crops_to_the_aspect() {
        // A 4x2 checker of 2x2 blocks, and the same image at twice the size:
        // both area-average to the same 2x1 output.
        let small = Rgb {
            width: 4,
            height: 2,
            data: (0..8)
                .flat_map(|i| {
                    let v = if (i % 4) < 2 { 200 } else { 40 };
                    [v, v, v]
                })
                .collect(),
        };
        let big = Rgb {
            width: 8,
            height: 4,
            data: (0..32)
                .flat_map(|i| {
                    let v = if (i % 8) < 4 { 200 } else { 40 };
                    [v, v, v]
                })
                .collect(),
        };
        let a = preprocess(&small, 2, 1, &unit()).unwrap();
        let b = preprocess(&big, 2, 1, &unit()).unwrap();
        assert_eq!(a, b);
        assert!((a[0] - 200.0 / 255.0).abs() < 1e-6 && (a[1] - 40.0 / 255.0).abs() < 1e-6);
        // A square input to a 2:1 output keeps the centre rows only.
        let sq = Rgb {
            width: 4,
            height: 4,
            data: (0..16)
                .flat_map(|i| {
                    let v = if (4..12).contains(&i) { 100 } else { 0 };
                    [v, v, v]
                })
                .collect(),
        };
        let c = preprocess(&sq, 2, 1, &unit()).unwrap();
        assert!(c.iter().all(|v| (v - 100.0 / 255.0).abs() < 1e-6), "{c:?}");
        assert!(preprocess(&sq, 0, 1, &unit()).is_err());
    }

    #[test]
    fn the_half_turn_matches_the_projection() {
        use skyloc_core::camera::Intrinsics;
        let k = Intrinsics::from_fov(64, 48, 60.0).unwrap();
        let pose = Pose::from_axis_angle([0.3, -0.2, 1.1], [5.0, -3.0, 40.0]).unwrap();
        let turned = half_turn_pose(&pose).unwrap();
        let x = [2.0, 1.5, -7.0];
        let px = |p: &Pose| {
            let c = p.transform_point(x);
            k.project(c).unwrap()
        };
        let (a, b) = (px(&pose), px(&turned));
        assert!((a[0] + b[0] - 64.0).abs() < 1e-9, "{a:?} {b:?}");
        assert!((a[1] + b[1] - 48.0).abs() < 1e-9, "{a:?} {b:?}");
        let mut img = vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        rotate_half_turn(&mut img, 3, 1);
        assert_eq!(img, vec![3.0, 2.0, 1.0, 6.0, 5.0, 4.0]);
    }

    #[test]
    fn photometric_augmentation_is_seeded_and_changes_the_image() {
        let img = Rgb {
            width: 8,
            height: 8,
            data: (0..192).map(|i| (i * 3 % 256) as u8).collect(),
        };
        let mut rng = SplitMix64::new(3);
        let a = Photometric::draw(&mut rng);
        assert_eq!(a.apply(&img, 9), a.apply(&img, 9));
        assert_ne!(a.apply(&img, 9).data, img.data);
    }
}

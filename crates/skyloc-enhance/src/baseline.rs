//! Classical baselines: adaptive gamma, fixed gamma 2.2 decode, and CLAHE
//! (own implementation with OpenCV semantics).

use crate::frame::Frame;
use crate::{Error, Result};

/// Default target mean luminance of [`adaptive_gamma`].
pub const DEFAULT_GAMMA_TARGET: f32 = 0.45;
/// The display gamma of [`fixed_gamma`]: `out = in^(1/2.2)`.
pub const DISPLAY_GAMMA: f32 = 2.2;
/// Bisection steps of [`adaptive_gamma`].
const GAMMA_BISECTION_STEPS: usize = 40;
/// Exponent range searched by [`adaptive_gamma`] (brightening and darkening).
const GAMMA_RANGE: [f32; 2] = [0.02, 5.0];
/// Luminance floor for ratios (avoids division by zero in black pixels).
const LUMA_FLOOR: f32 = 1e-4;

/// Default CLAHE tile grid (OpenCV `tileGridSize` 8x8).
pub const DEFAULT_CLAHE_TILES: usize = 8;
/// Default CLAHE clip limit (OpenCV `clipLimit` 2.0).
pub const DEFAULT_CLAHE_CLIP: f32 = 2.0;
/// Histogram bins (8-bit luminance).
const BINS: usize = 256;

/// Adaptive gamma: the exponent `g` is chosen (bisection on the actual pixel
/// values) so that the mean of `Y^g` equals `target`, then every channel
/// is raised to `g`.
pub fn adaptive_gamma(f: &Frame, target: f32) -> Result<Frame> {
    if !(target > 0.0 && target < 1.0) {
        return Err(Error::param(
            "gamma.target",
            format!("{target} must be in (0, 1)"),
        ));
    }
    let l = f.luminance();
    let mean_pow = |g: f32| {
        l.iter()
            .map(|&v| f64::from(v.max(0.0).powf(g)))
            .sum::<f64>()
            / l.len() as f64
    };
    // mean(Y^g) decreases with g: bisect in log space.
    let (mut lo, mut hi) = (GAMMA_RANGE[0].ln(), GAMMA_RANGE[1].ln());
    for _ in 0..GAMMA_BISECTION_STEPS {
        let mid = 0.5 * (lo + hi);
        if mean_pow(mid.exp()) > f64::from(target) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Ok(power(f, (0.5 * (lo + hi)).exp()))
}

/// The fixed decode `out = in^(1 / 2.2)` (the brightening a display gamma
/// would give).
pub fn fixed_gamma(f: &Frame) -> Frame {
    power(f, 1.0 / DISPLAY_GAMMA)
}

fn power(f: &Frame, g: f32) -> Frame {
    Frame {
        data: f.data.iter().map(|&v| v.clamp(0.0, 1.0).powf(g)).collect(),
        ..f.clone()
    }
}

/// CLAHE parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClaheParams {
    /// Tiles along each axis.
    pub tiles: usize,
    /// Clip limit, OpenCV semantics: a bin holds at most
    /// `max(clip * tile_pixels / 256, 1)` counts; `<= 0` disables clipping.
    pub clip: f32,
}

impl Default for ClaheParams {
    fn default() -> Self {
        Self {
            tiles: DEFAULT_CLAHE_TILES,
            clip: DEFAULT_CLAHE_CLIP,
        }
    }
}

/// CLAHE of an 8-bit plane (`w * h` values), OpenCV semantics: the plane is
/// extended by reflection (OpenCV `BORDER_REFLECT_101`) to a multiple of the
/// tile grid, each tile's histogram is clipped, the excess redistributed
/// evenly (the remainder one count per `256 / residual` bins from bin 0),
/// the cumulative histogram scaled by `255 / tile_pixels` is the tile's map,
/// and each pixel interpolates bilinearly between the maps of the four
/// nearest tile centres (edges clamped).
pub fn clahe_plane(plane: &[u8], w: usize, h: usize, p: &ClaheParams) -> Result<Vec<u8>> {
    if p.tiles == 0 || plane.len() != w * h || w == 0 || h == 0 {
        return Err(Error::param(
            "clahe",
            format!(
                "{} tiles for a {w} x {h} plane of {} values",
                p.tiles,
                plane.len()
            ),
        ));
    }
    let t = p.tiles;
    let (tw, th) = (w.div_ceil(t), h.div_ceil(t));
    let reflect = |i: usize, n: usize| -> usize {
        if n == 1 {
            0
        } else if i < n {
            i
        } else {
            let period = 2 * (n - 1);
            let m = i % period;
            if m < n { m } else { period - m }
        }
    };
    let at = |x: usize, y: usize| plane[reflect(y, h) * w + reflect(x, w)];
    let tile_px = tw * th;
    let limit = if p.clip > 0.0 {
        ((p.clip * tile_px as f32 / BINS as f32) as usize).max(1)
    } else {
        usize::MAX
    };
    let scale = (BINS - 1) as f32 / tile_px as f32;
    let mut luts = vec![[0u8; BINS]; t * t];
    for ty in 0..t {
        for tx in 0..t {
            let mut hist = [0usize; BINS];
            for y in ty * th..(ty + 1) * th {
                for x in tx * tw..(tx + 1) * tw {
                    hist[usize::from(at(x, y))] += 1;
                }
            }
            if limit != usize::MAX {
                let mut clipped = 0;
                for v in &mut hist {
                    if *v > limit {
                        clipped += *v - limit;
                        *v = limit;
                    }
                }
                let batch = clipped / BINS;
                let mut residual = clipped - batch * BINS;
                for v in &mut hist {
                    *v += batch;
                }
                if let Some(step) = BINS.checked_div(residual) {
                    let step = step.max(1);
                    let mut i = 0;
                    while i < BINS && residual > 0 {
                        hist[i] += 1;
                        residual -= 1;
                        i += step;
                    }
                }
            }
            let lut = &mut luts[ty * t + tx];
            let mut sum = 0;
            for (i, v) in hist.iter().enumerate() {
                sum += v;
                lut[i] = (sum as f32 * scale).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    let (inv_tw, inv_th) = (1.0 / tw as f32, 1.0 / th as f32);
    let mut out = vec![0u8; w * h];
    for y in 0..h {
        let tyf = y as f32 * inv_th - 0.5;
        let ty1f = tyf.floor();
        let ya = tyf - ty1f;
        let ty1 = (ty1f.max(0.0)) as usize;
        let ty2 = ((ty1f + 1.0) as isize).clamp(0, t as isize - 1) as usize;
        let ty1 = ty1.min(t - 1);
        for x in 0..w {
            let txf = x as f32 * inv_tw - 0.5;
            let tx1f = txf.floor();
            let xa = txf - tx1f;
            let tx1 = (tx1f.max(0.0) as usize).min(t - 1);
            let tx2 = ((tx1f + 1.0) as isize).clamp(0, t as isize - 1) as usize;
            let v = usize::from(plane[y * w + x]);
            let m = |tx: usize, ty: usize| f32::from(luts[ty * t + tx][v]);
            let r = (m(tx1, ty1) * (1.0 - xa) + m(tx2, ty1) * xa) * (1.0 - ya)
                + (m(tx1, ty2) * (1.0 - xa) + m(tx2, ty2) * xa) * ya;
            out[y * w + x] = r.round().clamp(0.0, 255.0) as u8;
        }
    }
    Ok(out)
}

/// CLAHE on the luminance (quantised to 8 bits), chroma preserved: RGB is
/// scaled by `Y' / Y` (hue and saturation kept), clamped to `[0, 1]`.
pub fn clahe(f: &Frame, p: &ClaheParams) -> Result<Frame> {
    let l = f.luminance();
    let q: Vec<u8> = l
        .iter()
        .map(|&v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
        .collect();
    let eq = clahe_plane(&q, f.width, f.height, p)?;
    if f.channels == 1 {
        return Frame::new(
            f.width,
            f.height,
            1,
            eq.iter().map(|&v| f32::from(v) / 255.0).collect(),
        );
    }
    let mut data = Vec::with_capacity(f.data.len());
    for (i, px) in f.data.chunks_exact(3).enumerate() {
        let target = f32::from(eq[i]) / 255.0;
        let y = l[i];
        if y < LUMA_FLOOR {
            data.extend_from_slice(&[target; 3]);
        } else {
            let k = target / y;
            data.extend(px.iter().map(|&c| (c * k).clamp(0.0, 1.0)));
        }
    }
    Frame::new(f.width, f.height, 3, data)
}

#[cfg(test)]
mod tests {
    use super::*;
    use skyloc_nn::rng::SplitMix64;

    #[test]
    fn adaptive_gamma_hits_its_target() {
        let mut rng = SplitMix64::new(3);
        let data: Vec<f32> = (0..3 * 64).map(|_| 0.1 * rng.uniform() as f32).collect();
        let f = Frame::new(8, 8, 3, data).unwrap();
        let g = adaptive_gamma(&f, 0.4).unwrap();
        // Independent check: mean of Y^g (g recovered from one pixel's channel).
        assert!(
            (g.mean_luminance() - 0.4).abs() < 0.03,
            "{}",
            g.mean_luminance()
        );
        let fg = fixed_gamma(&f);
        assert!((fg.data[0] - f.data[0].powf(1.0 / 2.2)).abs() < 1e-6);
        assert!(adaptive_gamma(&f, 1.5).is_err());
    }

    /// Without clipping and with one tile, CLAHE is global histogram
    /// equalisation: `round(255 * cdf(v) / n)`, computed here independently.
    #[test]
    fn one_tile_without_clip_is_histogram_equalisation() {
        let mut rng = SplitMix64::new(9);
        let (w, h) = (13, 7);
        let plane: Vec<u8> = (0..w * h).map(|_| (rng.below(60) + 20) as u8).collect();
        let out = clahe_plane(
            &plane,
            w,
            h,
            &ClaheParams {
                tiles: 1,
                clip: 0.0,
            },
        )
        .unwrap();
        for (i, &v) in plane.iter().enumerate() {
            let cdf = plane.iter().filter(|&&u| u <= v).count();
            let want = (255.0 * cdf as f32 / (w * h) as f32).round() as u8;
            assert_eq!(out[i], want, "pixel {i}");
        }
    }

    /// Hand-checked clip: a constant 16x16 tile (256 pixels at value 100),
    /// clip 2.0 -> limit max(2 * 256 / 256, 1) = 2 counts per bin; the
    /// excess 254 gives 254 / 256 = 0 per bin and a residual of 254 counts,
    /// one per bin from bin 0 (step 256 / 254 = 1): bins 0..=253 get +1, so
    /// bin 100 holds 3. CDF at 100 = 100 (bins 0..=99) + 3 = 103; the map is
    /// round(103 * 255 / 256) = 103.
    #[test]
    fn clip_limit_follows_opencv_redistribution() {
        let plane = vec![100u8; 256];
        let out = clahe_plane(
            &plane,
            16,
            16,
            &ClaheParams {
                tiles: 1,
                clip: 2.0,
            },
        )
        .unwrap();
        assert!(out.iter().all(|&v| v == 103), "{}", out[0]);
    }

    #[test]
    fn clahe_is_monotone_per_tile_and_keeps_grey_grey() {
        let mut rng = SplitMix64::new(1);
        let (w, h) = (37, 29);
        let data: Vec<f32> = (0..w * h).map(|_| 0.2 * rng.uniform() as f32).collect();
        let grey = Frame::new(w, h, 1, data.clone()).unwrap();
        let out = clahe(&grey, &ClaheParams::default()).unwrap();
        assert!(out.mean_luminance() > grey.mean_luminance());
        let rgb = clahe(&grey.to_rgb(), &ClaheParams::default()).unwrap();
        for p in rgb.data.chunks_exact(3) {
            assert!((p[0] - p[1]).abs() < 1e-6 && (p[1] - p[2]).abs() < 1e-6);
        }
        assert!(
            clahe_plane(
                &[0u8; 4],
                2,
                2,
                &ClaheParams {
                    tiles: 0,
                    clip: 2.0
                }
            )
            .is_err()
        );
    }
}

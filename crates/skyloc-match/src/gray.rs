//! The single-channel float image the detector works on, and the filters it
//! needs (separable Gaussian blur, 2x down- and up-sampling).

use crate::{Error, Result};
use rayon::prelude::*;
use skyloc_core::raster::Raster;

/// Kernel half-width in standard deviations (the tails beyond carry less
/// than 1e-4 of the weight).
const KERNEL_SIGMAS: f32 = 4.0;

/// Rec. 601 luma weights for R, G, B.
const LUMA: [f32; 3] = [0.299, 0.587, 0.114];

/// Full scale of an 8-bit sample.
const U8_MAX: f32 = 255.0;

/// A grey image with samples in `[0, 1]` (row-major), with a validity mask
/// (false where the source had no data: alpha 0 or the declared nodata).
#[derive(Debug, Clone, PartialEq)]
pub struct Gray {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// The samples.
    pub data: Vec<f32>,
}

impl Gray {
    /// An image of zeros.
    pub fn zeros(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            data: vec![0.0; width * height],
        }
    }

    /// The sample at `(x, y)`; the caller keeps it inside.
    #[inline]
    pub fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// Bilinear sample at pixel-centre coordinates (integer = centre),
    /// clamped to the border.
    pub fn sample(&self, x: f32, y: f32) -> f32 {
        let xm = (self.width - 1) as f32;
        let ym = (self.height - 1) as f32;
        let (x, y) = (x.clamp(0.0, xm), y.clamp(0.0, ym));
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let top = self.at(x0, y0) * (1.0 - fx) + self.at(x1, y0) * fx;
        let bottom = self.at(x0, y1) * (1.0 - fx) + self.at(x1, y1) * fx;
        top * (1.0 - fy) + bottom * fy
    }
}

/// Histogram bins of [`stretch`].
const STRETCH_BINS: usize = 1024;

/// Stretches the valid samples' `[lo, hi]` quantile range (fractions in
/// `[0, 1]`, `lo < hi`) linearly to `[0, 1]`, clamping beyond: a dark
/// night frame gets the contrast a daylight one has, so the detector's
/// absolute contrast threshold finds its keypoints (descriptors are
/// normalised and do not change under a gain). Quantiles come from a
/// 1024-bin histogram. A frame whose quantile range is flat, or at least
/// `max_range` wide (a well-exposed frame, left as the map is), is left
/// as it is. Returns whether it stretched.
pub fn stretch(g: &mut Gray, mask: &[bool], lo: f32, hi: f32, max_range: f32) -> bool {
    let mut hist = vec![0usize; STRETCH_BINS];
    let mut n = 0usize;
    for (v, &ok) in g.data.iter().zip(mask) {
        if ok {
            let b = ((v.clamp(0.0, 1.0) * (STRETCH_BINS - 1) as f32).round()) as usize;
            hist[b] += 1;
            n += 1;
        }
    }
    if n == 0 {
        return false;
    }
    let quantile = |q: f32| -> f32 {
        let target = ((q.clamp(0.0, 1.0) * n as f32) as usize).min(n - 1);
        let mut acc = 0usize;
        for (b, &c) in hist.iter().enumerate() {
            acc += c;
            if acc > target {
                return b as f32 / (STRETCH_BINS - 1) as f32;
            }
        }
        1.0
    };
    let (a, b) = (quantile(lo), quantile(hi));
    if b - a <= 1.0 / (STRETCH_BINS - 1) as f32 || b - a >= max_range {
        return false;
    }
    let gain = 1.0 / (b - a);
    for v in &mut g.data {
        *v = ((*v - a) * gain).clamp(0.0, 1.0);
    }
    true
}

/// The grey image of an 8-bit raster and its validity mask.
///
/// One band is grey; two are grey + alpha; three are RGB; four are RGBA.
/// Pixels with alpha 0, or whose samples all equal the raster's nodata
/// value, are invalid; invalid pixels take the mean of the valid ones, so
/// the border of the data makes no step of its own. Errors when the raster
/// is empty, has another band count, or has no valid pixel.
pub fn from_raster(raster: &Raster<u8>) -> Result<(Gray, Vec<bool>)> {
    let (w, h, bands) = (raster.width, raster.height, raster.bands);
    if w == 0 || h == 0 {
        return Err(Error::input("the image is empty"));
    }
    if !(1..=4).contains(&bands) || raster.data.len() != w * h * bands {
        return Err(Error::input(format!(
            "{bands} bands: an image has 1 (grey), 2 (grey + alpha), 3 (RGB) or 4 (RGBA)"
        )));
    }
    let nodata = raster
        .nodata
        .filter(|v| v.fract() == 0.0 && (0.0..=f64::from(u8::MAX)).contains(v))
        .map(|v| v as u8);
    let mut data = Vec::with_capacity(w * h);
    let mut mask = Vec::with_capacity(w * h);
    for px in raster.data.chunks_exact(bands) {
        let (value, alpha) = match bands {
            1 => (f32::from(px[0]), None),
            2 => (f32::from(px[0]), Some(px[1])),
            _ => {
                let v = LUMA[0] * f32::from(px[0])
                    + LUMA[1] * f32::from(px[1])
                    + LUMA[2] * f32::from(px[2]);
                (v, if bands == 4 { Some(px[3]) } else { None })
            }
        };
        let colour = if bands == 2 {
            &px[..1]
        } else {
            &px[..bands.min(3)]
        };
        let is_nodata = nodata.is_some_and(|n| colour.iter().all(|&s| s == n));
        mask.push(alpha != Some(0) && !is_nodata);
        data.push(value / U8_MAX);
    }
    let valid = mask.iter().filter(|&&m| m).count();
    if valid == 0 {
        return Err(Error::input(
            "the image has no valid pixel (all nodata or transparent)",
        ));
    }
    let mean = data
        .iter()
        .zip(&mask)
        .filter(|(_, m)| **m)
        .map(|(v, _)| f64::from(*v))
        .sum::<f64>()
        / valid as f64;
    for (v, m) in data.iter_mut().zip(&mask) {
        if !m {
            *v = mean as f32;
        }
    }
    Ok((
        Gray {
            width: w,
            height: h,
            data,
        },
        mask,
    ))
}

fn kernel(sigma: f32) -> Vec<f32> {
    let radius = ((sigma * KERNEL_SIGMAS).ceil() as usize).max(1);
    let mut k: Vec<f32> = (0..=2 * radius)
        .map(|i| {
            let d = i as f32 - radius as f32;
            (-d * d / (2.0 * sigma * sigma)).exp()
        })
        .collect();
    let sum: f32 = k.iter().sum();
    for v in &mut k {
        *v /= sum;
    }
    k
}

/// Mirror index (reflect-101: `-1 -> 1`, `n -> n - 2`) for a signed
/// position that may fall outside `0..n`.
#[inline]
fn reflect(i: isize, n: usize) -> usize {
    let n = n as isize;
    if n == 1 {
        return 0;
    }
    let period = 2 * (n - 1);
    let mut i = i.rem_euclid(period);
    if i >= n {
        i = period - i;
    }
    i as usize
}

/// Separable Gaussian blur with standard deviation `sigma` (pixels),
/// reflect-101 borders. `sigma <= 0` copies.
pub fn blur(src: &Gray, sigma: f32) -> Gray {
    if sigma <= 0.0 {
        return src.clone();
    }
    let k = kernel(sigma);
    let r = k.len() / 2;
    let (w, h) = (src.width, src.height);
    // Horizontal pass into `tmp`, one padded row at a time.
    let mut tmp = vec![0.0f32; w * h];
    tmp.par_chunks_mut(w).enumerate().for_each(|(y, out)| {
        let row = &src.data[y * w..(y + 1) * w];
        let padded: Vec<f32> = (0..w + 2 * r)
            .map(|i| row[reflect(i as isize - r as isize, w)])
            .collect();
        for (j, &kj) in k.iter().enumerate() {
            let seg = &padded[j..j + w];
            for (o, &s) in out.iter_mut().zip(seg) {
                *o += kj * s;
            }
        }
    });
    // Vertical pass: each output row is a weighted sum of input rows.
    let mut data = vec![0.0f32; w * h];
    data.par_chunks_mut(w).enumerate().for_each(|(y, out)| {
        for (j, &kj) in k.iter().enumerate() {
            let sy = reflect(y as isize + j as isize - r as isize, h);
            let row = &tmp[sy * w..(sy + 1) * w];
            for (o, &s) in out.iter_mut().zip(row) {
                *o += kj * s;
            }
        }
    });
    Gray {
        width: w,
        height: h,
        data,
    }
}

/// Every second pixel of every second row (`dst(x, y) = src(2x, 2y)`).
pub fn downsample(src: &Gray) -> Gray {
    let (w, h) = (src.width.div_ceil(2), src.height.div_ceil(2));
    let mut data = Vec::with_capacity(w * h);
    for y in 0..h {
        for x in 0..w {
            data.push(src.at(2 * x, 2 * y));
        }
    }
    Gray {
        width: w,
        height: h,
        data,
    }
}

/// Bilinear 2x enlargement; destination pixel `x` samples the source at
/// `(x + 0.5) / 2 - 0.5`.
pub fn upsample(src: &Gray) -> Gray {
    let (w, h) = (src.width * 2, src.height * 2);
    let mut data = vec![0.0f32; w * h];
    data.par_chunks_mut(w).enumerate().for_each(|(y, out)| {
        let sy = (y as f32 + 0.5) / 2.0 - 0.5;
        for (x, o) in out.iter_mut().enumerate() {
            *o = src.sample((x as f32 + 0.5) / 2.0 - 0.5, sy);
        }
    });
    Gray {
        width: w,
        height: h,
        data,
    }
}

/// Resample by `factor` (< 1 shrinks) with bilinear interpolation after an
/// anti-alias blur when shrinking. Pixel centres map as
/// `src = (dst + 0.5) / factor - 0.5`.
pub fn resize(src: &Gray, factor: f32) -> Gray {
    let w = ((src.width as f32 * factor).round() as usize).max(1);
    let h = ((src.height as f32 * factor).round() as usize).max(1);
    let smoothed;
    let from = if factor < 1.0 {
        // The blur that brings the shrunk image to about 0.5 px of
        // pre-existing blur.
        smoothed = blur(src, 0.5 * ((1.0 / (factor * factor)) - 1.0).sqrt());
        &smoothed
    } else {
        src
    };
    let mut data = vec![0.0f32; w * h];
    data.par_chunks_mut(w).enumerate().for_each(|(y, out)| {
        let sy = (y as f32 + 0.5) / factor - 0.5;
        for (x, o) in out.iter_mut().enumerate() {
            *o = from.sample((x as f32 + 0.5) / factor - 0.5, sy);
        }
    });
    Gray {
        width: w,
        height: h,
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blur_keeps_a_constant_and_spreads_an_impulse_with_unit_mass() {
        let mut g = Gray::zeros(31, 29);
        g.data.iter_mut().for_each(|v| *v = 0.25);
        let b = blur(&g, 2.0);
        assert!(b.data.iter().all(|v| (v - 0.25).abs() < 1e-6));
        let mut imp = Gray::zeros(41, 41);
        imp.data[20 * 41 + 20] = 1.0;
        let b = blur(&imp, 1.5);
        let sum: f32 = b.data.iter().sum();
        assert!((sum - 1.0).abs() < 1e-5);
        // Second moment along x equals sigma^2.
        let var: f32 = (0..41)
            .flat_map(|y| (0..41).map(move |x| (x, y)))
            .map(|(x, y)| b.at(x, y) * ((x as f32 - 20.0).powi(2)))
            .sum();
        assert!((var - 2.25).abs() < 0.01, "{var}");
    }

    #[test]
    fn reflect_mirrors_without_repeating_the_edge() {
        assert_eq!(reflect(-1, 5), 1);
        assert_eq!(reflect(-2, 5), 2);
        assert_eq!(reflect(5, 5), 3);
        assert_eq!(reflect(6, 5), 2);
        assert_eq!(reflect(3, 1), 0);
    }

    #[test]
    fn rasters_convert_with_alpha_and_nodata_masks() {
        let r = Raster {
            width: 2,
            height: 1,
            bands: 4,
            data: vec![255, 255, 255, 255, 10, 20, 30, 0],
            geo: None,
            crs: None,
            nodata: None,
        };
        let (g, m) = from_raster(&r).unwrap();
        assert_eq!(m, vec![true, false]);
        assert!((g.data[0] - 1.0).abs() < 1e-6);
        // The invalid pixel takes the valid mean.
        assert!((g.data[1] - 1.0).abs() < 1e-6);
        let mut grey = Raster {
            width: 2,
            height: 1,
            bands: 1,
            data: vec![0, 0],
            geo: None,
            crs: None,
            nodata: Some(0.0),
        };
        assert!(from_raster(&grey).is_err());
        grey.bands = 5;
        assert!(from_raster(&grey).is_err());
    }

    #[test]
    fn resampling_maps_pixel_centres() {
        let mut g = Gray::zeros(8, 8);
        for y in 0..8 {
            for x in 0..8 {
                g.data[y * 8 + x] = x as f32;
            }
        }
        let u = upsample(&g);
        // Destination 5 samples the source at 2.25.
        assert!((u.at(5, 3) - 2.25).abs() < 1e-6);
        let d = downsample(&u);
        assert_eq!((d.width, d.height), (8, 8));
        let r = resize(&g, 2.0);
        assert!((r.at(5, 3) - 2.25).abs() < 1e-6);
    }

    #[test]
    fn stretch_maps_the_quantile_range_to_the_unit_range() {
        let mut g = Gray {
            width: 100,
            height: 1,
            data: (0..100).map(|i| 0.05 + 0.001 * i as f32).collect(),
        };
        let mask = vec![true; 100];
        assert!(stretch(&mut g, &mask, 0.0, 1.0, 0.5));
        assert!(g.data[0] < 0.01 && g.data[99] > 0.99, "{:?}", &g.data[..3]);
        // Monotone, and a flat frame is left alone.
        assert!(g.data.windows(2).all(|w| w[0] <= w[1]));
        let mut flat = Gray {
            width: 4,
            height: 1,
            data: vec![0.3; 4],
        };
        assert!(!stretch(&mut flat, &[true; 4], 0.01, 0.99, 0.5));
        assert_eq!(flat.data, vec![0.3; 4]);
        // A well-exposed frame is left alone.
        let mut wide = Gray {
            width: 100,
            height: 1,
            data: (0..100).map(|i| 0.01 * i as f32).collect(),
        };
        let before = wide.data.clone();
        assert!(!stretch(&mut wide, &mask, 0.01, 0.99, 0.5));
        assert_eq!(wide.data, before);
    }
}

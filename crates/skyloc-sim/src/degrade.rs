//! Image degradations: low light, the MMGEO robustness cases (drop, shrink,
//! salt-and-pepper), motion blur, haze, and the appearance changes between
//! a map photo and a frame taken another day (season: colour and
//! vegetation shift; cloud shadows).
//!
//! Every degradation is a pure function of the clean image, its parameters
//! and a seed, returning a **new** image (the caller keeps the clean one for
//! pairing). Images are 8-bit sRGB `Raster<u8>` with 3 interleaved bands.
//! [`Degradation`] is the serialisable record of one applied degradation
//! (`{"kind":"low_light", ...}`), so a flight can store exactly what was done.
//!
//! Determinism: random numbers come from SplitMix64 streams derived from
//! `(seed, degradation, row)` (one stream per image row), so results are
//! byte-identical whatever the number of rayon threads.
//!
//! ## Colour
//!
//! Photometric operations (low light, haze) run on linear values obtained
//! with the exact sRGB transfer function (IEC 61966-2-1):
//! `lin = c / 12.92` for `c <= 0.04045`, else `((c + 0.055) / 1.055)^2.4`,
//! and back `c = 12.92 lin` for `lin <= 0.0031308`, else
//! `1.055 lin^(1/2.4) - 0.055`. Quantisation to 8 bits is
//! `round(255 c)` clamped to `[0, 255]`, evaluated exactly by comparing the
//! linear value with the 255 linear-domain rounding boundaries, so an
//! 8-bit value decoded and re-encoded is returned unchanged.
//!
//! ## Low-light sensor model ([`low_light`])
//!
//! Per pixel and channel, with `v` the input 8-bit value:
//!
//! 1. `L = srgb_to_linear(v / 255) * cast[ch]` (the colour cast models the
//!    illuminant; `[1, 1, 1]` when `None`),
//! 2. mean photo-electrons `λ = exposure * L * full_well_e`,
//! 3. electrons `e = Poisson(λ) + N(0, read_noise_e²)`. Poisson is sampled
//!    exactly (inversion) for `λ < 20` ([`POISSON_EXACT_BELOW`]), and as
//!    `max(0, round(λ + sqrt(λ) z))`, `z ~ N(0, 1)`, for `λ >= 20`,
//! 4. output linear value `gain * e / full_well_e`,
//! 5. back to 8 bits with the sRGB transfer (or `lin^(1/output_gamma)` when
//!    `output_gamma` is set), clamped and rounded.
//!
//! So before noise the mean linear value is `gain * exposure * L`, and the
//! variance of the output linear value is
//! `gain² (λ + read_noise_e²) / full_well_e²` (Poisson-Gaussian).
//!
//! Presets ([`LowLightParams::evening`], [`night`](LowLightParams::night),
//! [`dark_night`](LowLightParams::dark_night)):
//!
//! | preset | exposure | full_well_e | read_noise_e | gain | colour cast (R, G, B) |
//! |---|---|---|---|---|---|
//! | evening | 0.25 | 2000 | 3 | 2.0 | (1.0, 0.92, 0.80) warm |
//! | night | 0.05 | 1000 | 4 | 4.0 | (0.85, 0.90, 1.10) bluish |
//! | dark night | 0.01 | 1000 | 5 | 8.0 | (0.80, 0.85, 1.05) bluish |
//!
//! (net brightness `gain * exposure` = 0.5, 0.2, 0.08 of the day image).

pub(crate) mod rng;

use crate::{Error, Result};
use rayon::prelude::*;
use rng::SplitMix64;
use serde::{Deserialize, Serialize};
use skyloc_core::raster::Raster;

/// Poisson means below this are sampled exactly; see the module docs.
pub const POISSON_EXACT_BELOW: f64 = rng::POISSON_EXACT_BELOW;

/// Bands of the RGB images handled here.
const RGB: usize = 3;
/// Largest 8-bit value as a float.
const MAX_U8: f64 = 255.0;
/// Rec. 709 / sRGB luminance weights of linear R, G, B.
pub const LUMINANCE_WEIGHTS: [f64; 3] = [0.2126, 0.7152, 0.0722];
/// sRGB decode: below this encoded value the curve is linear.
const SRGB_DECODE_KNEE: f64 = 0.04045;
/// sRGB encode: below this linear value the curve is linear.
const SRGB_ENCODE_KNEE: f64 = 0.003_130_8;
/// Slope of the linear segment.
const SRGB_LINEAR_SLOPE: f64 = 12.92;
/// Offset of the power segment.
const SRGB_OFFSET: f64 = 0.055;
/// Exponent of the power segment.
const SRGB_EXPONENT: f64 = 2.4;

// Stream tags, one per degradation, so that two degradations with the same
// seed use independent random numbers.
const TAG_LOW_LIGHT: u64 = 1;
const TAG_DROP: u64 = 2;
const TAG_SALT_PEPPER: u64 = 3;
const TAG_CLOUD_SHADOW: u64 = 4;

/// Exact sRGB decoding of an encoded value in `[0, 1]` to linear.
pub fn srgb_to_linear(c: f64) -> f64 {
    if c <= SRGB_DECODE_KNEE {
        c / SRGB_LINEAR_SLOPE
    } else {
        ((c + SRGB_OFFSET) / (1.0 + SRGB_OFFSET)).powf(SRGB_EXPONENT)
    }
}

/// Exact sRGB encoding of a linear value in `[0, 1]`.
pub fn linear_to_srgb(l: f64) -> f64 {
    if l <= SRGB_ENCODE_KNEE {
        SRGB_LINEAR_SLOPE * l
    } else {
        (1.0 + SRGB_OFFSET) * l.powf(1.0 / SRGB_EXPONENT) - SRGB_OFFSET
    }
}

/// Linear value of every 8-bit sRGB code.
fn decode_lut() -> [f64; 256] {
    let mut lut = [0.0; 256];
    for (i, v) in lut.iter_mut().enumerate() {
        *v = srgb_to_linear(i as f64 / MAX_U8);
    }
    lut
}

/// Resolution of the quantiser's starting table (a power of two, so that
/// `i / QUANT_TABLE` and `floor(lin * QUANT_TABLE)` are exact).
const QUANT_TABLE: usize = 4096;

/// Quantiser from linear values to 8-bit codes of a monotone transfer.
struct Quantiser {
    /// `bounds[k]` = linear value whose encoding is `(k + 0.5) / 255`.
    bounds: [f64; 255],
    /// `start[i]` = the code of the linear value `i / QUANT_TABLE`, a lower
    /// bound of the code of every value in `[i, i + 1) / QUANT_TABLE`.
    start: Vec<u8>,
}

impl Quantiser {
    /// For the sRGB transfer (`gamma = None`) or `c = lin^(1/gamma)`.
    fn new(gamma: Option<f64>) -> Self {
        let mut bounds = [0.0; 255];
        for (k, b) in bounds.iter_mut().enumerate() {
            let c = (k as f64 + 0.5) / MAX_U8;
            *b = match gamma {
                None => srgb_to_linear(c),
                Some(g) => c.powf(g),
            };
        }
        let start = (0..=QUANT_TABLE)
            .map(|i| {
                let lin = i as f64 / QUANT_TABLE as f64;
                bounds.partition_point(|&b| b <= lin) as u8
            })
            .collect();
        Self { bounds, start }
    }

    /// `round(255 encode(lin))`, clamped (NaN gives 0): the exact count of
    /// boundaries `<= lin`, found from the table's lower bound by a short
    /// linear scan.
    #[inline]
    fn quantise(&self, lin: f64) -> u8 {
        if lin.is_nan() || lin <= 0.0 {
            return self.bounds.partition_point(|&b| b <= lin.max(0.0)) as u8;
        }
        if lin >= 1.0 {
            return self.bounds.partition_point(|&b| b <= lin) as u8;
        }
        let i = (lin * QUANT_TABLE as f64) as usize;
        let mut code = self.start.get(i).copied().unwrap_or(0);
        while let Some(&b) = self.bounds.get(usize::from(code)) {
            if b > lin {
                break;
            }
            code += 1;
        }
        code
    }

    /// The reference: binary search over the boundaries.
    #[cfg(test)]
    fn quantise_reference(&self, lin: f64) -> u8 {
        self.bounds.partition_point(|&b| b <= lin) as u8
    }
}

fn check_rgb(img: &Raster<u8>) -> Result<()> {
    let expected = img
        .width
        .checked_mul(img.height)
        .and_then(|n| n.checked_mul(RGB));
    if img.bands != RGB || expected != Some(img.data.len()) {
        return Err(Error::params(format!(
            "degradations need a 3-band RGB raster, got {} x {} x {} with {} samples",
            img.width,
            img.height,
            img.bands,
            img.data.len()
        )));
    }
    if img.width == 0 || img.height == 0 {
        return Err(Error::params("degradations need a non-empty image"));
    }
    Ok(())
}

/// A copy of `img`'s metadata with new samples.
fn with_data(img: &Raster<u8>, data: Vec<u8>) -> Raster<u8> {
    Raster {
        width: img.width,
        height: img.height,
        bands: img.bands,
        data,
        geo: img.geo,
        crs: img.crs.clone(),
        nodata: img.nodata,
    }
}

fn finite_in(v: f64, lo: f64, hi: f64, what: &str) -> Result<()> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(Error::params(format!(
            "{what} = {v} must be in [{lo}, {hi}]"
        )))
    }
}

fn positive(v: f64, what: &str) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::params(format!(
            "{what} = {v} must be finite and positive"
        )))
    }
}

/// Mean linear luminance of an sRGB image, in `[0, 1]`:
/// the mean over pixels of `0.2126 R + 0.7152 G + 0.0722 B` of the linear
/// (decoded) values ([`LUMINANCE_WEIGHTS`]).
pub fn mean_luminance(img: &Raster<u8>) -> Result<f64> {
    check_rgb(img)?;
    let lut = decode_lut();
    let row_len = img.width * RGB;
    // Per-row sums collected in order, then summed serially: deterministic.
    let rows: Vec<f64> = img
        .data
        .par_chunks(row_len)
        .map(|row| {
            row.chunks_exact(RGB)
                .map(|p| {
                    LUMINANCE_WEIGHTS[0] * lut[usize::from(p[0])]
                        + LUMINANCE_WEIGHTS[1] * lut[usize::from(p[1])]
                        + LUMINANCE_WEIGHTS[2] * lut[usize::from(p[2])]
                })
                .sum()
        })
        .collect();
    Ok(rows.iter().sum::<f64>() / (img.width * img.height) as f64)
}

// ---------------------------------------------------------------------------
// Low light
// ---------------------------------------------------------------------------

/// Parameters of [`low_light`]; the model is in the module docs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LowLightParams {
    /// Scale of the linear scene radiance (1 = the day image), `> 0`.
    pub exposure: f64,
    /// Photo-electrons of a linear value 1.0 at exposure 1 (full-well
    /// capacity over gain), `> 0`; smaller = more shot noise.
    pub full_well_e: f64,
    /// Read noise standard deviation, electrons, `>= 0`.
    pub read_noise_e: f64,
    /// Digital gain applied after the noise (auto-exposure / ISO), `> 0`.
    pub gain: f64,
    /// Multipliers of the linear R, G, B radiance (illuminant colour), or
    /// `None` for none.
    pub colour_cast: Option<[f64; 3]>,
    /// Output transfer `c = lin^(1/gamma)`; `None` = the exact sRGB curve.
    pub output_gamma: Option<f64>,
}

impl Default for LowLightParams {
    /// The "night" preset.
    fn default() -> Self {
        Self::night()
    }
}

impl LowLightParams {
    /// "Evening": exposure 0.25, full well 2000 e-, read noise 3 e-, gain 2,
    /// warm cast (1.0, 0.92, 0.80).
    pub fn evening() -> Self {
        Self {
            exposure: 0.25,
            full_well_e: 2000.0,
            read_noise_e: 3.0,
            gain: 2.0,
            colour_cast: Some([1.0, 0.92, 0.80]),
            output_gamma: None,
        }
    }

    /// "Night": exposure 0.05, full well 1000 e-, read noise 4 e-, gain 4,
    /// bluish cast (0.85, 0.90, 1.10).
    pub fn night() -> Self {
        Self {
            exposure: 0.05,
            full_well_e: 1000.0,
            read_noise_e: 4.0,
            gain: 4.0,
            colour_cast: Some([0.85, 0.90, 1.10]),
            output_gamma: None,
        }
    }

    /// "Dark night": exposure 0.01, full well 1000 e-, read noise 5 e-,
    /// gain 8, bluish cast (0.80, 0.85, 1.05).
    pub fn dark_night() -> Self {
        Self {
            exposure: 0.01,
            full_well_e: 1000.0,
            read_noise_e: 5.0,
            gain: 8.0,
            colour_cast: Some([0.80, 0.85, 1.05]),
            output_gamma: None,
        }
    }

    /// Errors unless every parameter is in its domain.
    pub fn validate(&self) -> Result<()> {
        positive(self.exposure, "low_light.exposure")?;
        positive(self.full_well_e, "low_light.full_well_e")?;
        positive(self.gain, "low_light.gain")?;
        finite_in(self.read_noise_e, 0.0, f64::MAX, "low_light.read_noise_e")?;
        if let Some(c) = self.colour_cast {
            for v in c {
                finite_in(v, 0.0, f64::MAX, "low_light.colour_cast")?;
            }
        }
        if let Some(g) = self.output_gamma {
            positive(g, "low_light.output_gamma")?;
        }
        Ok(())
    }
}

/// The low-light sensor simulation of the module docs.
pub fn low_light(img: &Raster<u8>, params: &LowLightParams, seed: u64) -> Result<Raster<u8>> {
    check_rgb(img)?;
    params.validate()?;
    let lut = decode_lut();
    let q = Quantiser::new(params.output_gamma);
    let cast = params.colour_cast.unwrap_or([1.0; 3]);
    let to_e = params.exposure * params.full_well_e;
    let to_out = params.gain / params.full_well_e;
    let row_len = img.width * RGB;
    let mut out = vec![0u8; img.data.len()];
    out.par_chunks_mut(row_len)
        .zip(img.data.par_chunks(row_len))
        .enumerate()
        .for_each(|(row, (dst, src))| {
            let mut rng = SplitMix64::stream(seed, TAG_LOW_LIGHT, row as u64);
            for (i, (d, &s)) in dst.iter_mut().zip(src).enumerate() {
                let lambda = to_e * lut[usize::from(s)] * cast[i % RGB];
                let mut e = rng.poisson(lambda);
                if params.read_noise_e > 0.0 {
                    e += params.read_noise_e * rng.normal();
                }
                *d = q.quantise(e * to_out);
            }
        });
    Ok(with_data(img, out))
}

// ---------------------------------------------------------------------------
// MMGEO robustness cases
// ---------------------------------------------------------------------------

/// Default block size of [`drop_blocks`], pixels.
pub const DEFAULT_DROP_BLOCK_PX: usize = 16;

/// Parameters of [`drop_blocks`] (MMGEO "drop 70 %").
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DropParams {
    /// Fraction of the image area to black out, `[0, 1]`.
    pub fraction: f64,
    /// Side of the square blocks, pixels (`>= 1`).
    pub block_px: usize,
    /// Colour of the dropped pixels.
    pub fill: [u8; 3],
}

impl Default for DropParams {
    fn default() -> Self {
        Self {
            fraction: 0.7,
            block_px: DEFAULT_DROP_BLOCK_PX,
            fill: [0; 3],
        }
    }
}

/// Blacks out exactly `round(fraction * width * height)` pixels: the image
/// is tiled into `block_px` squares (smaller at the right and bottom edges),
/// the blocks are visited in a seeded random order (Fisher-Yates) and filled
/// whole while they fit; the last one is filled partly (its first pixels in
/// raster order within the block), so the count is exact to the pixel.
pub fn drop_blocks(img: &Raster<u8>, params: &DropParams, seed: u64) -> Result<Raster<u8>> {
    check_rgb(img)?;
    finite_in(params.fraction, 0.0, 1.0, "drop.fraction")?;
    if params.block_px == 0 {
        return Err(Error::params("drop.block_px must be at least 1"));
    }
    let (w, h, b) = (img.width, img.height, params.block_px);
    let (bc, br) = (w.div_ceil(b), h.div_ceil(b));
    let total = w * h;
    let mut remaining = (params.fraction * total as f64).round() as usize;
    let mut order: Vec<usize> = (0..bc * br).collect();
    let mut rng = SplitMix64::stream(seed, TAG_DROP, 0);
    for i in (1..order.len()).rev() {
        let j = rng.below(i as u64 + 1) as usize;
        order.swap(i, j);
    }
    let mut out = img.data.clone();
    for block in order {
        if remaining == 0 {
            break;
        }
        let (c0, r0) = ((block % bc) * b, (block / bc) * b);
        let (c1, r1) = ((c0 + b).min(w), (r0 + b).min(h));
        'rows: for r in r0..r1 {
            for c in c0..c1 {
                if remaining == 0 {
                    break 'rows;
                }
                let k = (r * w + c) * RGB;
                if let Some(px) = out.get_mut(k..k + RGB) {
                    px.copy_from_slice(&params.fill);
                }
                remaining -= 1;
            }
        }
    }
    Ok(with_data(img, out))
}

/// Parameters of [`shrink`] (MMGEO "shrink to 20 %").
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ShrinkParams {
    /// Linear scale of the intermediate image, `(0, 1]`.
    pub factor: f64,
}

impl Default for ShrinkParams {
    fn default() -> Self {
        Self { factor: 0.2 }
    }
}

/// Source pixels and weights of each destination pixel of an exact
/// area-average (box) downsample from `n` to `m` pixels.
fn area_weights(n: usize, m: usize) -> Vec<Vec<(usize, f32)>> {
    let scale = n as f64 / m as f64;
    (0..m)
        .map(|j| {
            let s0 = j as f64 * scale;
            let s1 = (j + 1) as f64 * scale;
            let i0 = s0.floor() as usize;
            let i1 = (s1.ceil() as usize).min(n);
            (i0..i1)
                .filter_map(|i| {
                    let overlap = (s1.min(i as f64 + 1.0) - s0.max(i as f64)) / scale;
                    (overlap > 0.0).then_some((i, overlap as f32))
                })
                .collect()
        })
        .collect()
}

/// Bilinear taps (pixel-centre aligned, edge-clamped) to upsample from `m`
/// to `n` pixels: `(i0, i1, weight of i1)`.
fn bilinear_taps(m: usize, n: usize) -> Vec<(usize, usize, f32)> {
    let scale = m as f64 / n as f64;
    (0..n)
        .map(|x| {
            let u = ((x as f64 + 0.5) * scale - 0.5).clamp(0.0, (m - 1) as f64);
            let i0 = u.floor() as usize;
            let i1 = (i0 + 1).min(m - 1);
            (i0, i1, (u - i0 as f64) as f32)
        })
        .collect()
}

/// Shrinks to `max(1, round(factor * size))` per axis by exact area
/// averaging, then enlarges back to the original size by bilinear
/// interpolation (pixel-centre aligned, edges clamped); computed in `f32`
/// on the 8-bit values, rounded at the end. Deterministic, no seed.
pub fn shrink(img: &Raster<u8>, params: &ShrinkParams) -> Result<Raster<u8>> {
    check_rgb(img)?;
    if !(params.factor.is_finite() && params.factor > 0.0 && params.factor <= 1.0) {
        return Err(Error::params(format!(
            "shrink.factor = {} must be in (0, 1]",
            params.factor
        )));
    }
    let (w, h) = (img.width, img.height);
    let w2 = ((w as f64 * params.factor).round() as usize).clamp(1, w);
    let h2 = ((h as f64 * params.factor).round() as usize).clamp(1, h);
    let (wx, wy) = (area_weights(w, w2), area_weights(h, h2));
    // Horizontal area average: h x w2.
    let mut tmp = vec![0f32; h * w2 * RGB];
    tmp.par_chunks_mut(w2 * RGB)
        .zip(img.data.par_chunks(w * RGB))
        .for_each(|(dst, src)| {
            for (j, taps) in wx.iter().enumerate() {
                let mut acc = [0f32; RGB];
                for &(i, wt) in taps {
                    for (ch, a) in acc.iter_mut().enumerate() {
                        *a += wt * f32::from(src[i * RGB + ch]);
                    }
                }
                dst[j * RGB..(j + 1) * RGB].copy_from_slice(&acc);
            }
        });
    // Vertical area average: h2 x w2.
    let mut small = vec![0f32; h2 * w2 * RGB];
    small
        .par_chunks_mut(w2 * RGB)
        .enumerate()
        .for_each(|(j, dst)| {
            for &(i, wt) in &wy[j] {
                let src = &tmp[i * w2 * RGB..(i + 1) * w2 * RGB];
                for (d, s) in dst.iter_mut().zip(src) {
                    *d += wt * s;
                }
            }
        });
    // Bilinear back to h x w.
    let (tx, ty) = (bilinear_taps(w2, w), bilinear_taps(h2, h));
    let mut out = vec![0u8; w * h * RGB];
    out.par_chunks_mut(w * RGB)
        .enumerate()
        .for_each(|(y, dst)| {
            let (r0, r1, fy) = ty[y];
            let row0 = &small[r0 * w2 * RGB..(r0 + 1) * w2 * RGB];
            let row1 = &small[r1 * w2 * RGB..(r1 + 1) * w2 * RGB];
            for (x, &(c0, c1, fx)) in tx.iter().enumerate() {
                for ch in 0..RGB {
                    let a = row0[c0 * RGB + ch] * (1.0 - fx) + row0[c1 * RGB + ch] * fx;
                    let b = row1[c0 * RGB + ch] * (1.0 - fx) + row1[c1 * RGB + ch] * fx;
                    let v = a * (1.0 - fy) + b * fy;
                    dst[x * RGB + ch] = v.round().clamp(0.0, 255.0) as u8;
                }
            }
        });
    Ok(with_data(img, out))
}

/// Parameters of [`salt_pepper`] (MMGEO "2 % salt-and-pepper").
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SaltPepperParams {
    /// Fraction of the pixels replaced, `[0, 1]`.
    pub fraction: f64,
    /// Probability that a replaced pixel is white (else black), `[0, 1]`.
    pub salt_probability: f64,
}

impl Default for SaltPepperParams {
    fn default() -> Self {
        Self {
            fraction: 0.02,
            salt_probability: 0.5,
        }
    }
}

/// Sets exactly `round(fraction * width * height)` distinct pixels (all
/// three bands) to white (255) with probability `salt_probability`, else to
/// black; the pixels are a uniform random subset drawn by Floyd's algorithm.
pub fn salt_pepper(img: &Raster<u8>, params: &SaltPepperParams, seed: u64) -> Result<Raster<u8>> {
    check_rgb(img)?;
    finite_in(params.fraction, 0.0, 1.0, "salt_pepper.fraction")?;
    finite_in(
        params.salt_probability,
        0.0,
        1.0,
        "salt_pepper.salt_probability",
    )?;
    let n = img.width * img.height;
    let k = ((params.fraction * n as f64).round() as usize).min(n);
    let mut rng = SplitMix64::stream(seed, TAG_SALT_PEPPER, 0);
    // 0 = untouched, 1 = pepper, 2 = salt.
    let mut chosen = vec![0u8; n];
    for j in n - k..n {
        let t = rng.below(j as u64 + 1) as usize;
        let pick = if chosen[t] == 0 { t } else { j };
        chosen[pick] = if rng.uniform() < params.salt_probability {
            2
        } else {
            1
        };
    }
    let mut out = img.data.clone();
    for (px, &c) in out.chunks_exact_mut(RGB).zip(&chosen) {
        match c {
            1 => px.fill(0),
            2 => px.fill(u8::MAX),
            _ => {}
        }
    }
    Ok(with_data(img, out))
}

// ---------------------------------------------------------------------------
// Motion blur
// ---------------------------------------------------------------------------

/// Parameters of [`motion_blur`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MotionBlurParams {
    /// Length of the blur line, pixels (`>= 1`; 1 = no blur).
    pub length_px: f64,
    /// Direction of the line in the image, degrees counter-clockwise from
    /// the image +x (right) axis as displayed (image y points down).
    pub angle_deg: f64,
}

impl Default for MotionBlurParams {
    fn default() -> Self {
        Self {
            length_px: 9.0,
            angle_deg: 0.0,
        }
    }
}

/// Largest accepted blur length, pixels.
pub const MAX_BLUR_LENGTH_PX: f64 = 1024.0;

/// The normalised line kernel: `n = max(1, round(length_px))` points 1 px
/// apart on the segment centred on the pixel, each splatted bilinearly;
/// returns non-zero taps `(dx, dy, weight)` in raster order.
fn line_kernel(params: &MotionBlurParams) -> Vec<(isize, isize, f32)> {
    let n = (params.length_px.round() as usize).max(1);
    let (s, c) = params.angle_deg.to_radians().sin_cos();
    let radius = n.div_ceil(2) as isize + 1;
    let side = (2 * radius + 1) as usize;
    let mut grid = vec![0f64; side * side];
    for i in 0..n {
        let t = i as f64 - (n as f64 - 1.0) / 2.0;
        let (x, y) = (t * c, -t * s);
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        for (dx, dy, wt) in [
            (0, 0, (1.0 - fx) * (1.0 - fy)),
            (1, 0, fx * (1.0 - fy)),
            (0, 1, (1.0 - fx) * fy),
            (1, 1, fx * fy),
        ] {
            let gx = (x0 as isize + dx + radius) as usize;
            let gy = (y0 as isize + dy + radius) as usize;
            if let Some(g) = grid.get_mut(gy * side + gx) {
                *g += wt;
            }
        }
    }
    let sum: f64 = grid.iter().sum();
    grid.iter()
        .enumerate()
        .filter(|(_, w)| **w > 1e-9)
        .map(|(k, w)| {
            (
                (k % side) as isize - radius,
                (k / side) as isize - radius,
                (w / sum) as f32,
            )
        })
        .collect()
}

/// Linear motion blur: correlation with the normalised line kernel of
/// [`MotionBlurParams`] (symmetric, so also a convolution), edges clamped,
/// on the 8-bit values in `f32`, rounded.
pub fn motion_blur(img: &Raster<u8>, params: &MotionBlurParams) -> Result<Raster<u8>> {
    check_rgb(img)?;
    finite_in(
        params.length_px,
        1.0,
        MAX_BLUR_LENGTH_PX,
        "motion_blur.length_px",
    )?;
    if !params.angle_deg.is_finite() {
        return Err(Error::params("motion_blur.angle_deg must be finite"));
    }
    let taps = line_kernel(params);
    let (w, h) = (img.width as isize, img.height as isize);
    let row_len = img.width * RGB;
    let src = &img.data;
    let mut out = vec![0u8; img.data.len()];
    out.par_chunks_mut(row_len)
        .enumerate()
        .for_each(|(y, dst)| {
            let y = y as isize;
            let mut acc = vec![0f32; row_len];
            for &(dx, dy, wt) in &taps {
                let sy = (y + dy).clamp(0, h - 1) as usize;
                let srow = &src[sy * row_len..(sy + 1) * row_len];
                // Interior: x + dx inside the row, a straight slice offset.
                let x0 = (-dx).clamp(0, w);
                let x1 = (w - dx).clamp(x0, w);
                let (a0, a1) = (x0 as usize * RGB, x1 as usize * RGB);
                if a1 > a0 {
                    let s0 = (x0 + dx) as usize * RGB;
                    for (a, &s) in acc[a0..a1].iter_mut().zip(&srow[s0..s0 + (a1 - a0)]) {
                        *a += wt * f32::from(s);
                    }
                }
                // Edges: clamped.
                for x in (0..x0).chain(x1..w) {
                    let sx = (x + dx).clamp(0, w - 1) as usize;
                    let (a, s) = (x as usize * RGB, sx * RGB);
                    for ch in 0..RGB {
                        acc[a + ch] += wt * f32::from(srow[s + ch]);
                    }
                }
            }
            for (d, a) in dst.iter_mut().zip(&acc) {
                *d = a.round().clamp(0.0, 255.0) as u8;
            }
        });
    Ok(with_data(img, out))
}

// ---------------------------------------------------------------------------
// Haze
// ---------------------------------------------------------------------------

/// Parameters of [`haze`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HazeParams {
    /// Extinction coefficient, per metre (`>= 0`; 0.001 ≈ 3 km visibility
    /// by Koschmieder's `V = 3.912 / beta`).
    pub beta_per_m: f64,
    /// Airlight colour, 8-bit sRGB (linearised before use).
    pub airlight: [u8; 3],
    /// Distance used for every pixel when no depth is given, metres.
    pub distance_m: f64,
}

impl Default for HazeParams {
    fn default() -> Self {
        Self {
            beta_per_m: 0.002,
            airlight: [200, 205, 215],
            distance_m: 300.0,
        }
    }
}

/// Koschmieder haze in linear light: `I = J t + A (1 - t)`,
/// `t = exp(-beta d)`, with `d` the depth of the pixel (z along the optical
/// axis, used as the distance; metres) when `depth` is given, else
/// `distance_m`. Pixels whose depth is NaN or infinite (no surface, sky)
/// get `t = 0` (pure airlight); negative depths count as 0.
pub fn haze(
    img: &Raster<u8>,
    depth: Option<&Raster<f32>>,
    params: &HazeParams,
) -> Result<Raster<u8>> {
    check_rgb(img)?;
    finite_in(params.beta_per_m, 0.0, f64::MAX, "haze.beta_per_m")?;
    finite_in(params.distance_m, 0.0, f64::MAX, "haze.distance_m")?;
    if let Some(d) = depth
        && (d.width != img.width
            || d.height != img.height
            || d.bands != 1
            || d.data.len() != img.width * img.height)
    {
        return Err(Error::params(format!(
            "haze: depth is {} x {} x {} ({} samples), the image is {} x {}",
            d.width,
            d.height,
            d.bands,
            d.data.len(),
            img.width,
            img.height
        )));
    }
    let lut = decode_lut();
    let q = Quantiser::new(None);
    let a = params.airlight.map(|v| lut[usize::from(v)]);
    let constant_t = (-params.beta_per_m * params.distance_m).exp();
    let row_len = img.width * RGB;
    let mut out = vec![0u8; img.data.len()];
    out.par_chunks_mut(row_len)
        .zip(img.data.par_chunks(row_len))
        .enumerate()
        .for_each(|(y, (dst, src))| {
            for (x, (dp, sp)) in dst
                .chunks_exact_mut(RGB)
                .zip(src.chunks_exact(RGB))
                .enumerate()
            {
                let t = match depth {
                    None => constant_t,
                    Some(d) => {
                        let z = d.data.get(y * img.width + x).copied().unwrap_or(f32::NAN);
                        if z.is_finite() {
                            (-params.beta_per_m * f64::from(z).max(0.0)).exp()
                        } else {
                            0.0
                        }
                    }
                };
                for ch in 0..RGB {
                    let j = lut[usize::from(sp[ch])];
                    dp[ch] = q.quantise(j * t + a[ch] * (1.0 - t));
                }
            }
        });
    Ok(with_data(img, out))
}

// ---------------------------------------------------------------------------
// Appearance change: season, cloud shadows
// ---------------------------------------------------------------------------

/// Parameters of [`season`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SeasonParams {
    /// White-balance gains per channel (R, G, B) in linear light.
    pub gains: [f64; 3],
    /// Saturation factor about the pixel's linear luminance (1: unchanged,
    /// 0: grey).
    pub saturation: f64,
    /// Hue rotation of vegetation, degrees (negative: green towards yellow
    /// and brown, as in autumn).
    pub vegetation_hue_deg: f64,
    /// Brightness factor of vegetation (leaf loss, dry grass).
    pub vegetation_value: f64,
}

impl Default for SeasonParams {
    fn default() -> Self {
        Self::autumn()
    }
}

impl SeasonParams {
    /// Autumn: a warmer light, less saturated, foliage turned towards
    /// yellow-brown.
    pub fn autumn() -> Self {
        Self {
            gains: [1.06, 1.0, 0.88],
            saturation: 0.85,
            vegetation_hue_deg: -50.0,
            vegetation_value: 0.9,
        }
    }

    /// Winter: a cold light, washed-out colours, bare vegetation.
    pub fn winter() -> Self {
        Self {
            gains: [0.95, 1.0, 1.1],
            saturation: 0.55,
            vegetation_hue_deg: -70.0,
            vegetation_value: 0.8,
        }
    }
}

/// Largest accepted white-balance gain and saturation factor.
const MAX_SEASON_FACTOR: f64 = 4.0;
/// A pixel is vegetation in proportion to how far green exceeds the
/// larger of red and blue, reaching full weight at this share of the
/// 8-bit range.
const VEGETATION_FULL_MARGIN: f64 = 0.08;

/// Hue rotation of an sRGB colour in HSV, `(r, g, b)` in [0, 1].
fn rotate_hue(rgb: [f64; 3], deg: f64, value: f64) -> [f64; 3] {
    let [r, g, b] = rgb;
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let delta = max - min;
    if delta <= 0.0 {
        return rgb.map(|c| c * value);
    }
    let mut h = if max == r {
        60.0 * ((g - b) / delta).rem_euclid(6.0)
    } else if max == g {
        60.0 * ((b - r) / delta + 2.0)
    } else {
        60.0 * ((r - g) / delta + 4.0)
    };
    h = (h + deg).rem_euclid(360.0);
    let (v, sat) = (max * value, delta / max);
    let c = v * sat;
    let x = c * (1.0 - ((h / 60.0).rem_euclid(2.0) - 1.0).abs());
    let m = v - c;
    let (r1, g1, b1) = match (h / 60.0) as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    [r1 + m, g1 + m, b1 + m]
}

/// Another season (or another day's light) than the map photo's: each
/// pixel's vegetation weight `w = clamp((g - max(r, b)) / 0.08, 0, 1)`
/// (8-bit values over 255) blends its colour with its hue rotated by
/// `vegetation_hue_deg` and scaled by `vegetation_value` (HSV, sRGB
/// values); then, in linear light, the white-balance `gains` and the
/// `saturation` about the luminance `Y` ([`LUMINANCE_WEIGHTS`]):
/// `c' = Y + saturation (gain c - Y)`. Deterministic, no randomness.
pub fn season(img: &Raster<u8>, params: &SeasonParams) -> Result<Raster<u8>> {
    check_rgb(img)?;
    for (i, g) in params.gains.iter().enumerate() {
        finite_in(*g, 0.0, MAX_SEASON_FACTOR, &format!("season.gains[{i}]"))?;
    }
    finite_in(
        params.saturation,
        0.0,
        MAX_SEASON_FACTOR,
        "season.saturation",
    )?;
    finite_in(
        params.vegetation_hue_deg,
        -360.0,
        360.0,
        "season.vegetation_hue_deg",
    )?;
    finite_in(
        params.vegetation_value,
        0.0,
        MAX_SEASON_FACTOR,
        "season.vegetation_value",
    )?;
    let q = Quantiser::new(None);
    let row_len = img.width * RGB;
    let mut out = vec![0u8; img.data.len()];
    out.par_chunks_mut(row_len)
        .zip(img.data.par_chunks(row_len))
        .for_each(|(dst, src)| {
            for (dp, sp) in dst.chunks_exact_mut(RGB).zip(src.chunks_exact(RGB)) {
                let c = [sp[0], sp[1], sp[2]].map(|v| f64::from(v) / MAX_U8);
                let w = ((c[1] - c[0].max(c[2])) / VEGETATION_FULL_MARGIN).clamp(0.0, 1.0);
                let shifted = if w > 0.0 {
                    let t = rotate_hue(c, params.vegetation_hue_deg, params.vegetation_value);
                    [0, 1, 2].map(|k| (c[k] + w * (t[k] - c[k])).clamp(0.0, 1.0))
                } else {
                    c
                };
                let lin = [0, 1, 2].map(|k| srgb_to_linear(shifted[k]) * params.gains[k]);
                let y: f64 = lin.iter().zip(LUMINANCE_WEIGHTS).map(|(v, w)| v * w).sum();
                for k in 0..RGB {
                    dp[k] = q.quantise(y + params.saturation * (lin[k] - y));
                }
            }
        });
    Ok(with_data(img, out))
}

/// Parameters of [`cloud_shadow`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CloudShadowParams {
    /// Shadow blobs per million pixels.
    pub clouds_per_megapixel: f64,
    /// Radius of a blob (its Gaussian sigma), as a share of the image's
    /// longer side.
    pub radius_share: f64,
    /// Linear-light attenuation at a blob's centre (0: none, 1: black).
    pub darkness: f64,
}

impl Default for CloudShadowParams {
    fn default() -> Self {
        Self {
            clouds_per_megapixel: 12.0,
            radius_share: 0.08,
            darkness: 0.55,
        }
    }
}

/// Most shadow blobs one image may get.
const MAX_CLOUDS: usize = 10_000;

/// Cloud shadows: soft-edged dark patches where the map photo had sun.
/// `n = round(clouds_per_megapixel * w * h / 1e6)` blobs (at least one
/// when the rate is positive) at uniform positions with sigma
/// `radius_share * max(w, h) * (0.5 + u)`, `u ~ U[0, 1)`; the shadow
/// field `s = min(1, Σ exp(-d² / 2σ²))` multiplies linear light by
/// `1 - darkness * s`. Random numbers: one SplitMix64 stream of
/// `(seed, cloud shadow)`, per blob x, y, u. Another sun angle's
/// geometric shadows (buildings, trees) are not modelled: the renderer's
/// lighting is fixed.
pub fn cloud_shadow(img: &Raster<u8>, params: &CloudShadowParams, seed: u64) -> Result<Raster<u8>> {
    check_rgb(img)?;
    finite_in(
        params.clouds_per_megapixel,
        0.0,
        f64::MAX,
        "cloud_shadow.clouds_per_megapixel",
    )?;
    finite_in(params.radius_share, 0.0, 1.0, "cloud_shadow.radius_share")?;
    finite_in(params.darkness, 0.0, 1.0, "cloud_shadow.darkness")?;
    let (w, h) = (img.width as f64, img.height as f64);
    let rate = params.clouds_per_megapixel * w * h / 1e6;
    let n = if rate > 0.0 {
        (rate.round() as usize).clamp(1, MAX_CLOUDS)
    } else {
        0
    };
    let mut rng = SplitMix64::stream(seed, TAG_CLOUD_SHADOW, 0);
    let base = params.radius_share * w.max(h);
    let blobs: Vec<(f64, f64, f64)> = (0..n)
        .map(|_| {
            let (x, y) = (rng.uniform() * w, rng.uniform() * h);
            let sigma = base * (0.5 + rng.uniform());
            (x, y, sigma)
        })
        .filter(|b| b.2 > 0.0)
        .collect();
    let lut = decode_lut();
    let q = Quantiser::new(None);
    let row_len = img.width * RGB;
    let mut out = vec![0u8; img.data.len()];
    out.par_chunks_mut(row_len)
        .zip(img.data.par_chunks(row_len))
        .enumerate()
        .for_each(|(y, (dst, src))| {
            let py = y as f64 + 0.5;
            for (x, (dp, sp)) in dst
                .chunks_exact_mut(RGB)
                .zip(src.chunks_exact(RGB))
                .enumerate()
            {
                let px = x as f64 + 0.5;
                let field: f64 = blobs
                    .iter()
                    .map(|&(bx, by, s)| {
                        (-((px - bx).powi(2) + (py - by).powi(2)) / (2.0 * s * s)).exp()
                    })
                    .sum();
                let att = 1.0 - params.darkness * field.min(1.0);
                for ch in 0..RGB {
                    dp[ch] = q.quantise(lut[usize::from(sp[ch])] * att);
                }
            }
        });
    Ok(with_data(img, out))
}

/// Names of the degradation presets of [`preset`].
pub const PRESETS: &[&str] = &[
    "night",
    "evening",
    "dark-night",
    "autumn",
    "winter",
    "cloud-shadows",
    "blur",
    "haze",
    "appearance",
];

/// Length of the presets' light motion blur, pixels.
const PRESET_BLUR_PX: f64 = 5.0;
/// Length of the `appearance` preset's blur, pixels.
const PRESET_APPEARANCE_BLUR_PX: f64 = 3.0;
/// Direction of the presets' motion blur, degrees.
const PRESET_BLUR_DEG: f64 = 30.0;

/// A named chain of degradations: the low-light presets, the season
/// presets, cloud shadows, a light motion blur (5 px), haze, and
/// `appearance` (the map photo from another day: autumn, cloud shadows
/// and a 3 px blur). `None` for an unknown name ([`PRESETS`] lists them).
pub fn preset(name: &str) -> Option<Vec<Degradation>> {
    let blur = |length_px| {
        Degradation::MotionBlur(MotionBlurParams {
            length_px,
            angle_deg: PRESET_BLUR_DEG,
        })
    };
    Some(match name {
        "night" => vec![Degradation::LowLight(LowLightParams::night())],
        "evening" => vec![Degradation::LowLight(LowLightParams::evening())],
        "dark-night" => vec![Degradation::LowLight(LowLightParams::dark_night())],
        "autumn" => vec![Degradation::Season(SeasonParams::autumn())],
        "winter" => vec![Degradation::Season(SeasonParams::winter())],
        "cloud-shadows" => vec![Degradation::CloudShadow(CloudShadowParams::default())],
        "blur" => vec![blur(PRESET_BLUR_PX)],
        "haze" => vec![Degradation::Haze(HazeParams::default())],
        "appearance" => vec![
            Degradation::Season(SeasonParams::autumn()),
            Degradation::CloudShadow(CloudShadowParams::default()),
            blur(PRESET_APPEARANCE_BLUR_PX),
        ],
        _ => return None,
    })
}

// ---------------------------------------------------------------------------
// The record
// ---------------------------------------------------------------------------

/// One degradation with its parameters, serialised with a `kind` tag, e.g.
/// `{"kind":"low_light","exposure":0.05,...}` or
/// `{"kind":"salt_pepper","fraction":0.02,"salt_probability":0.5}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Degradation {
    /// [`low_light`].
    LowLight(LowLightParams),
    /// [`drop_blocks`].
    Drop(DropParams),
    /// [`shrink`].
    Shrink(ShrinkParams),
    /// [`salt_pepper`].
    SaltPepper(SaltPepperParams),
    /// [`motion_blur`].
    MotionBlur(MotionBlurParams),
    /// [`haze`].
    Haze(HazeParams),
    /// [`season`].
    Season(SeasonParams),
    /// [`cloud_shadow`].
    CloudShadow(CloudShadowParams),
}

impl Degradation {
    /// The `kind` tag.
    pub fn kind(&self) -> &'static str {
        match self {
            Degradation::LowLight(_) => "low_light",
            Degradation::Drop(_) => "drop",
            Degradation::Shrink(_) => "shrink",
            Degradation::SaltPepper(_) => "salt_pepper",
            Degradation::MotionBlur(_) => "motion_blur",
            Degradation::Haze(_) => "haze",
            Degradation::Season(_) => "season",
            Degradation::CloudShadow(_) => "cloud_shadow",
        }
    }

    /// Applies the degradation; `depth` is used by haze only, `seed` by the
    /// random ones (low light, drop, salt-and-pepper, cloud shadow).
    pub fn apply(
        &self,
        img: &Raster<u8>,
        depth: Option<&Raster<f32>>,
        seed: u64,
    ) -> Result<Raster<u8>> {
        match self {
            Degradation::LowLight(p) => low_light(img, p, seed),
            Degradation::Drop(p) => drop_blocks(img, p, seed),
            Degradation::Shrink(p) => shrink(img, p),
            Degradation::SaltPepper(p) => salt_pepper(img, p, seed),
            Degradation::MotionBlur(p) => motion_blur(img, p),
            Degradation::Haze(p) => haze(img, depth, p),
            Degradation::Season(p) => season(img, p),
            Degradation::CloudShadow(p) => cloud_shadow(img, p, seed),
        }
    }

    /// Applies a chain of degradations in order; stage `i` uses the seed
    /// `seed + i` (wrapping).
    pub fn apply_all(
        chain: &[Degradation],
        img: &Raster<u8>,
        depth: Option<&Raster<f32>>,
        seed: u64,
    ) -> Result<Raster<u8>> {
        let mut cur = img.clone();
        for (i, d) in chain.iter().enumerate() {
            cur = d.apply(&cur, depth, seed.wrapping_add(i as u64))?;
        }
        Ok(cur)
    }
}

#[cfg(test)]
mod tests;

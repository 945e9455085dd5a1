//! Image quality: PSNR, SSIM (Wang et al. 2004 / scikit-image with
//! `gaussian_weights=True, sigma=1.5, use_sample_covariance=False`), and
//! two no-reference statistics: the SNR and Immerkaer's noise sigma.

use serde::Serialize;

use crate::{Error, Result};

/// SSIM constant K1.
pub const SSIM_K1: f64 = 0.01;
/// SSIM constant K2.
pub const SSIM_K2: f64 = 0.03;
/// SSIM Gaussian sigma.
pub const SSIM_SIGMA: f64 = 1.5;
/// SSIM window radius (11 x 11 window; scipy's `int(3.5 * 1.5 + 0.5)`).
pub const SSIM_RADIUS: usize = 5;
/// ITU-R BT.601 luma weights (R, G, B), as OpenCV/PIL grey conversion.
pub const LUMA_BT601: [f64; 3] = [0.299, 0.587, 0.114];

/// An interleaved image of f64 samples in `[0, max]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Width.
    pub width: usize,
    /// Height.
    pub height: usize,
    /// Channels (1 grey, 3 RGB, 4 RGBA: alpha ignored by [`luminance`]).
    pub channels: usize,
    /// Row-major interleaved samples.
    pub data: Vec<f64>,
}

impl Image {
    /// Checks the sizes.
    pub fn new(width: usize, height: usize, channels: usize, data: Vec<f64>) -> Result<Self> {
        if width
            .checked_mul(height)
            .and_then(|p| p.checked_mul(channels))
            != Some(data.len())
            || channels == 0
        {
            return Err(Error::invalid(format!(
                "{} samples for {width} x {height} x {channels}",
                data.len()
            )));
        }
        if data.iter().any(|v| !v.is_finite()) {
            return Err(Error::invalid("non-finite sample"));
        }
        Ok(Self {
            width,
            height,
            channels,
            data,
        })
    }

    /// Channel `c` as a plane.
    pub fn channel(&self, c: usize) -> Vec<f64> {
        self.data
            .iter()
            .skip(c)
            .step_by(self.channels)
            .copied()
            .collect()
    }
}

/// Luminance plane: BT.601 weights for 3/4 channels, the channel itself for 1-2.
pub fn luminance(img: &Image) -> Vec<f64> {
    if img.channels >= 3 {
        img.data
            .chunks_exact(img.channels)
            .map(|p| LUMA_BT601[0] * p[0] + LUMA_BT601[1] * p[1] + LUMA_BT601[2] * p[2])
            .collect()
    } else {
        img.channel(0)
    }
}

fn same_shape(a: &Image, b: &Image) -> Result<()> {
    if (a.width, a.height, a.channels) != (b.width, b.height, b.channels) {
        return Err(Error::invalid("images differ in size or channels"));
    }
    Ok(())
}

/// PSNR over all samples: `10 log10(max^2 / MSE)` (infinity when identical).
pub fn psnr(a: &Image, b: &Image, max: f64) -> Result<f64> {
    same_shape(a, b)?;
    if a.data.is_empty() {
        return Err(Error::invalid("empty image"));
    }
    let mse = a
        .data
        .iter()
        .zip(&b.data)
        .map(|(x, y)| (x - y).powi(2))
        .sum::<f64>()
        / a.data.len() as f64;
    Ok(10.0 * (max * max / mse).log10())
}

fn gaussian_kernel() -> Vec<f64> {
    let r = SSIM_RADIUS as i64;
    let w: Vec<f64> = (-r..=r)
        .map(|x| (-0.5 * (x * x) as f64 / (SSIM_SIGMA * SSIM_SIGMA)).exp())
        .collect();
    let s: f64 = w.iter().sum();
    w.into_iter().map(|v| v / s).collect()
}

/// Gaussian-weighted mean over the interior ("valid") windows.
fn filter_valid(p: &[f64], w: usize, h: usize, k: &[f64]) -> (Vec<f64>, usize, usize) {
    let n = k.len();
    let (ow, oh) = (w + 1 - n, h + 1 - n);
    let mut tmp = vec![0.0; ow * h];
    for y in 0..h {
        for x in 0..ow {
            tmp[y * ow + x] = k
                .iter()
                .enumerate()
                .map(|(i, kv)| kv * p[y * w + x + i])
                .sum();
        }
    }
    let mut out = vec![0.0; ow * oh];
    for y in 0..oh {
        for x in 0..ow {
            out[y * ow + x] = k
                .iter()
                .enumerate()
                .map(|(i, kv)| kv * tmp[(y + i) * ow + x])
                .sum();
        }
    }
    (out, ow, oh)
}

/// Mean SSIM of two planes (`w x h`, data range `max`), averaged over
/// the windows that lie inside the image (skimage crops the same border).
pub fn ssim_plane(a: &[f64], b: &[f64], w: usize, h: usize, max: f64) -> Result<f64> {
    let n = 2 * SSIM_RADIUS + 1;
    if w < n || h < n || a.len() != w * h || b.len() != w * h {
        return Err(Error::invalid(format!(
            "SSIM needs planes of at least {n} x {n}"
        )));
    }
    let k = gaussian_kernel();
    let prod = |f: &dyn Fn(f64, f64) -> f64| -> Vec<f64> {
        a.iter().zip(b).map(|(x, y)| f(*x, *y)).collect()
    };
    let (ux, _, _) = filter_valid(a, w, h, &k);
    let (uy, _, _) = filter_valid(b, w, h, &k);
    let (uxx, _, _) = filter_valid(&prod(&|x, _| x * x), w, h, &k);
    let (uyy, _, _) = filter_valid(&prod(&|_, y| y * y), w, h, &k);
    let (uxy, _, _) = filter_valid(&prod(&|x, y| x * y), w, h, &k);
    let c1 = (SSIM_K1 * max).powi(2);
    let c2 = (SSIM_K2 * max).powi(2);
    let mut sum = 0.0;
    for i in 0..ux.len() {
        let (mx, my) = (ux[i], uy[i]);
        let vx = uxx[i] - mx * mx;
        let vy = uyy[i] - my * my;
        let vxy = uxy[i] - mx * my;
        sum +=
            ((2.0 * mx * my + c1) * (2.0 * vxy + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2));
    }
    Ok(sum / ux.len() as f64)
}

/// SSIM results, labelled.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct SsimReport {
    /// SSIM of the BT.601 luminance.
    pub luminance: f64,
    /// SSIM per channel.
    pub per_channel: Vec<f64>,
    /// Mean of the per-channel values (skimage `channel_axis=-1`).
    pub channel_mean: f64,
}

/// SSIM on luminance and per channel.
pub fn ssim(a: &Image, b: &Image, max: f64) -> Result<SsimReport> {
    same_shape(a, b)?;
    let luminance = ssim_plane(&luminance(a), &luminance(b), a.width, a.height, max)?;
    let per_channel = (0..a.channels)
        .map(|c| ssim_plane(&a.channel(c), &b.channel(c), a.width, a.height, max))
        .collect::<Result<Vec<_>>>()?;
    let channel_mean = per_channel.iter().sum::<f64>() / per_channel.len() as f64;
    Ok(SsimReport {
        luminance,
        per_channel,
        channel_mean,
    })
}

/// No-reference SNR of the luminance: `20 log10(mean / std)` (population
/// std), in dB.
pub fn snr_db(img: &Image) -> Result<f64> {
    let l = luminance(img);
    if l.is_empty() {
        return Err(Error::invalid("empty image"));
    }
    let n = l.len() as f64;
    let mean = l.iter().sum::<f64>() / n;
    let std = (l.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
    Ok(20.0 * (mean / std).log10())
}

/// Immerkaer's Laplacian-difference kernel (3 x 3, row-major): it cancels
/// any locally planar signal, leaving mostly noise.
pub const IMMERKAER_KERNEL: [f64; 9] = [1.0, -2.0, 1.0, -2.0, 4.0, -2.0, 1.0, -2.0, 1.0];

/// No-reference noise standard deviation of the luminance (J. Immerkaer,
/// "Fast noise variance estimation", CVIU 64(2), 1996):
/// `sigma = sqrt(pi / 2) / (6 (W - 2) (H - 2)) * sum |I * N|` over the
/// interior pixels, `N` = [`IMMERKAER_KERNEL`]. In the image's units; for
/// i.i.d. Gaussian noise on a smooth image it estimates the noise sigma.
pub fn noise_sigma(img: &Image) -> Result<f64> {
    let (w, h) = (img.width, img.height);
    if w < 3 || h < 3 {
        return Err(Error::invalid(format!(
            "noise_sigma needs at least 3 x 3 pixels, got {w} x {h}"
        )));
    }
    let l = luminance(img);
    let mut sum = 0.0;
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let mut acc = 0.0;
            for dy in 0..3 {
                for dx in 0..3 {
                    acc += IMMERKAER_KERNEL[dy * 3 + dx] * l[(y + dy - 1) * w + x + dx - 1];
                }
            }
            sum += acc.abs();
        }
    }
    Ok((std::f64::consts::PI / 2.0).sqrt() * sum / (6.0 * ((w - 2) * (h - 2)) as f64))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(w: usize, h: usize, c: usize, f: impl Fn(usize, usize, usize) -> f64) -> Image {
        let mut d = Vec::with_capacity(w * h * c);
        for y in 0..h {
            for x in 0..w {
                for k in 0..c {
                    d.push(f(x, y, k));
                }
            }
        }
        Image::new(w, h, c, d).unwrap()
    }

    #[test]
    fn psnr_and_ssim_basics() {
        let a = ramp(16, 16, 1, |x, y, _| ((x * 7 + y * 13) % 256) as f64);
        assert_eq!(psnr(&a, &a, 255.0).unwrap(), f64::INFINITY);
        assert!((ssim(&a, &a, 255.0).unwrap().luminance - 1.0).abs() < 1e-12);
        // constant offset of 5: MSE 25 -> PSNR = 10 log10(255^2/25)
        let b = ramp(16, 16, 1, |x, y, _| ((x * 7 + y * 13) % 256) as f64 + 5.0);
        assert!((psnr(&a, &b, 255.0).unwrap() - 10.0 * (65025.0f64 / 25.0).log10()).abs() < 1e-12);
        assert!(ssim(&a, &b, 255.0).unwrap().luminance < 1.0);
        assert!(ssim_plane(&[0.0; 100], &[0.0; 100], 10, 10, 255.0).is_err());
        let k = gaussian_kernel();
        assert_eq!(k.len(), 11);
        assert!((k.iter().sum::<f64>() - 1.0).abs() < 1e-15);
    }

    /// Constants from scikit-image 0.26.0 (`structural_similarity(a, b,
    /// data_range=255, gaussian_weights=True, sigma=1.5,
    /// use_sample_covariance=False[, channel_axis=-1])`,
    /// `peak_signal_noise_ratio(a, b, data_range=255)`), computed once on
    /// these formula images.
    #[test]
    fn matches_scikit_image() {
        let (w, h) = (32, 24);
        let av = |x: usize, y: usize| ((x * 7 + y * 13) % 256) as f64;
        let bv =
            |x: usize, y: usize| (av(x, y) + ((x * 3 + y * 5) % 11) as f64 - 5.0).clamp(0.0, 255.0);
        let a = ramp(w, h, 1, |x, y, _| av(x, y));
        let b = ramp(w, h, 1, |x, y, _| bv(x, y));
        assert!((ssim(&a, &b, 255.0).unwrap().luminance - 0.994_843_591_675_502_3).abs() < 1e-12);
        assert!((psnr(&a, &b, 255.0).unwrap() - 38.177_994_544_951_375).abs() < 1e-10);
        let g = |x: usize, y: usize| (av(x, y) * 0.5 + (x * 3) as f64) % 256.0;
        let ra = ramp(w, h, 3, |x, y, c| [av(x, y), g(x, y), 255.0 - av(x, y)][c]);
        let rb = ramp(w, h, 3, |x, y, c| {
            [
                bv(x, y),
                (g(x, y) + ((x + y) % 7) as f64 - 3.0).clamp(0.0, 255.0),
                255.0 - bv(x, y),
            ][c]
        });
        assert!(
            (ssim(&ra, &rb, 255.0).unwrap().channel_mean - 0.994_781_605_416_443_2).abs() < 1e-12
        );
    }

    #[test]
    fn snr_by_hand() {
        // values 10 and 30 in equal numbers: mean 20, std 10 -> 20 log10(2)
        let a = ramp(4, 4, 1, |x, _, _| if x % 2 == 0 { 10.0 } else { 30.0 });
        assert!((snr_db(&a).unwrap() - 20.0 * 2f64.log10()).abs() < 1e-12);
    }

    #[test]
    fn noise_sigma_recovers_gaussian_noise_on_a_plane() {
        // A tilted plane (cancelled exactly by the kernel) plus N(0, 0.05^2)
        // noise from a Box-Muller stream; the estimate is within 3 %.
        let sigma = 0.05;
        let mut state = 0x1234_5678_9abc_def0_u64;
        let mut uniform = || {
            // SplitMix64, independent of the crate under test.
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        };
        let (w, h) = (256, 256);
        let mut d = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                let (u1, u2) = (uniform().max(1e-300), uniform());
                let n = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
                d.push(0.2 + 0.001 * x as f64 + 0.0005 * y as f64 + sigma * n);
            }
        }
        let img = Image::new(w, h, 1, d).unwrap();
        let est = noise_sigma(&img).unwrap();
        assert!((est / sigma - 1.0).abs() < 0.03, "{est}");
        let clean = ramp(32, 32, 3, |x, y, _| 0.1 * x as f64 + 0.2 * y as f64);
        assert!(noise_sigma(&clean).unwrap() < 1e-12);
        assert!(noise_sigma(&ramp(2, 5, 1, |_, _, _| 0.0)).is_err());
    }
}

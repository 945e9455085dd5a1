//! The training loss (candle): `w_l1 * L1 + w_ssim * (1 - SSIM) + w_grad *
//! multi-scale gradient L1`.
//!
//! - SSIM (Wang et al. 2004) with a 7x7 box window (valid positions only),
//!   `C1 = (0.01)^2`, `C2 = (0.03)^2` for a data range of 1, per channel,
//!   averaged. The box filter is a separable sum of shifted views
//!   (candle has no backward for stride-1 average pooling).
//! - The perceptual substitute (no pretrained VGG offline): L1 between the
//!   x and y finite differences of prediction and target at scales 1, 2
//!   and 4 (2x2 average pooling between scales), averaged over scales.

use candle_core::Tensor as CTensor;
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// SSIM window side.
pub const SSIM_WINDOW: usize = 7;
/// SSIM `K1` (C1 = (K1 * range)^2).
pub const SSIM_K1: f64 = 0.01;
/// SSIM `K2` (C2 = (K2 * range)^2).
pub const SSIM_K2: f64 = 0.03;
/// Gradient-loss scales (each a 2x average pooling of the previous).
pub const GRADIENT_SCALES: usize = 3;

/// Loss weights.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LossWeights {
    /// Pixel L1.
    pub l1: f64,
    /// `1 - SSIM`.
    pub ssim: f64,
    /// Multi-scale gradient L1.
    pub gradient: f64,
}

impl Default for LossWeights {
    fn default() -> Self {
        Self {
            l1: 1.0,
            ssim: 0.5,
            gradient: 0.5,
        }
    }
}

/// The loss parts and their weighted sum (scalar tensors).
#[derive(Debug)]
pub struct LossParts {
    /// The weighted total (differentiable).
    pub total: CTensor,
    /// Pixel L1.
    pub l1: f64,
    /// Mean SSIM.
    pub ssim: f64,
    /// Gradient L1.
    pub gradient: f64,
}

fn c(e: candle_core::Error) -> Error {
    Error::train(e)
}

/// Mean of a 7x7 (`SSIM_WINDOW`) box over valid positions of `[N,C,H,W]`.
fn box_mean(x: &CTensor) -> Result<CTensor> {
    let (_, _, h, w) = x.dims4().map_err(c)?;
    let k = SSIM_WINDOW;
    if h < k || w < k {
        return Err(Error::param(
            "loss",
            format!("{h} x {w} is below the SSIM window {k}"),
        ));
    }
    let mut sx = x.narrow(3, 0, w - k + 1).map_err(c)?;
    for i in 1..k {
        sx = (sx + x.narrow(3, i, w - k + 1).map_err(c)?).map_err(c)?;
    }
    let mut s = sx.narrow(2, 0, h - k + 1).map_err(c)?;
    for i in 1..k {
        s = (s + sx.narrow(2, i, h - k + 1).map_err(c)?).map_err(c)?;
    }
    s.affine(1.0 / (k * k) as f64, 0.0).map_err(c)
}

/// Mean SSIM of `[N,C,H,W]` tensors in `[0, 1]` (a scalar tensor).
pub fn ssim(a: &CTensor, b: &CTensor) -> Result<CTensor> {
    let c1 = SSIM_K1 * SSIM_K1;
    let c2 = SSIM_K2 * SSIM_K2;
    let ma = box_mean(a)?;
    let mb = box_mean(b)?;
    let saa = (box_mean(&a.sqr().map_err(c)?)? - ma.sqr().map_err(c)?).map_err(c)?;
    let sbb = (box_mean(&b.sqr().map_err(c)?)? - mb.sqr().map_err(c)?).map_err(c)?;
    let sab = (box_mean(&(a * b).map_err(c)?)? - (&ma * &mb).map_err(c)?).map_err(c)?;
    let num = ((&ma * &mb).map_err(c)?.affine(2.0, c1).map_err(c)?
        * sab.affine(2.0, c2).map_err(c)?)
    .map_err(c)?;
    let den = ((ma.sqr().map_err(c)? + mb.sqr().map_err(c)?)
        .map_err(c)?
        .affine(1.0, c1)
        .map_err(c)?
        * (saa + sbb).map_err(c)?.affine(1.0, c2).map_err(c)?)
    .map_err(c)?;
    (num / den).map_err(c)?.mean_all().map_err(c)
}

/// Mean absolute difference of the x and y finite differences.
fn gradient_l1(a: &CTensor, b: &CTensor) -> Result<CTensor> {
    let (_, _, h, w) = a.dims4().map_err(c)?;
    let dx = |t: &CTensor| -> Result<CTensor> {
        (t.narrow(3, 1, w - 1).map_err(c)? - t.narrow(3, 0, w - 1).map_err(c)?).map_err(c)
    };
    let dy = |t: &CTensor| -> Result<CTensor> {
        (t.narrow(2, 1, h - 1).map_err(c)? - t.narrow(2, 0, h - 1).map_err(c)?).map_err(c)
    };
    let lx = (dx(a)? - dx(b)?)
        .map_err(c)?
        .abs()
        .map_err(c)?
        .mean_all()
        .map_err(c)?;
    let ly = (dy(a)? - dy(b)?)
        .map_err(c)?
        .abs()
        .map_err(c)?
        .mean_all()
        .map_err(c)?;
    (lx + ly).map_err(c)
}

/// Multi-scale gradient loss: [`GRADIENT_SCALES`] scales, averaged.
pub fn multiscale_gradient(a: &CTensor, b: &CTensor) -> Result<CTensor> {
    let (mut a, mut b) = (a.clone(), b.clone());
    let mut total = gradient_l1(&a, &b)?;
    for _ in 1..GRADIENT_SCALES {
        a = a.avg_pool2d(2).map_err(c)?;
        b = b.avg_pool2d(2).map_err(c)?;
        total = (total + gradient_l1(&a, &b)?).map_err(c)?;
    }
    total.affine(1.0 / GRADIENT_SCALES as f64, 0.0).map_err(c)
}

/// The weighted loss of `pred` against `target` (`[N,3,H,W]`, H, W >= 16).
pub fn loss(pred: &CTensor, target: &CTensor, w: &LossWeights) -> Result<LossParts> {
    let l1 = (pred - target)
        .map_err(c)?
        .abs()
        .map_err(c)?
        .mean_all()
        .map_err(c)?;
    let s = ssim(pred, target)?;
    let g = multiscale_gradient(pred, target)?;
    let total = ((l1.affine(w.l1, 0.0).map_err(c)? + s.affine(-w.ssim, w.ssim).map_err(c)?)
        .map_err(c)?
        + g.affine(w.gradient, 0.0).map_err(c)?)
    .map_err(c)?;
    let scalar = |t: &CTensor| -> Result<f64> {
        t.to_dtype(candle_core::DType::F64)
            .map_err(c)?
            .to_scalar::<f64>()
            .map_err(c)
    };
    Ok(LossParts {
        l1: scalar(&l1)?,
        ssim: scalar(&s)?,
        gradient: scalar(&g)?,
        total,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};
    use skyloc_nn::rng::SplitMix64;

    fn rand(shape: (usize, usize, usize, usize), seed: u64) -> (Vec<f32>, CTensor) {
        let mut rng = SplitMix64::new(seed);
        let n = shape.0 * shape.1 * shape.2 * shape.3;
        let v: Vec<f32> = (0..n).map(|_| rng.uniform() as f32).collect();
        let t = CTensor::from_vec(v.clone(), shape, &Device::Cpu).unwrap();
        (v, t)
    }

    /// SSIM of one plane against an independent naive f64 loop.
    #[test]
    fn ssim_matches_a_naive_computation() {
        let (h, w) = (10, 12);
        let (a, ta) = rand((1, 1, h, w), 1);
        let (b0, _) = rand((1, 1, h, w), 2);
        let b: Vec<f32> = a.iter().zip(&b0).map(|(x, y)| 0.7 * x + 0.3 * y).collect();
        let tb = CTensor::from_vec(b.clone(), (1, 1, h, w), &Device::Cpu).unwrap();
        let got: f32 = ssim(&ta, &tb).unwrap().to_scalar().unwrap();
        let k = SSIM_WINDOW;
        let (c1, c2) = (SSIM_K1 * SSIM_K1, SSIM_K2 * SSIM_K2);
        let mut sum = 0.0;
        let mut n = 0.0;
        for y in 0..=h - k {
            for x in 0..=w - k {
                let (mut ma, mut mb, mut aa, mut bb, mut ab) = (0.0, 0.0, 0.0, 0.0, 0.0);
                for dy in 0..k {
                    for dx in 0..k {
                        let i = (y + dy) * w + x + dx;
                        let (p, q) = (f64::from(a[i]), f64::from(b[i]));
                        ma += p;
                        mb += q;
                        aa += p * p;
                        bb += q * q;
                        ab += p * q;
                    }
                }
                let m = (k * k) as f64;
                let (ma, mb) = (ma / m, mb / m);
                let (va, vb, cov) = (aa / m - ma * ma, bb / m - mb * mb, ab / m - ma * mb);
                sum += ((2.0 * ma * mb + c1) * (2.0 * cov + c2))
                    / ((ma * ma + mb * mb + c1) * (va + vb + c2));
                n += 1.0;
            }
        }
        assert!(
            (f64::from(got) - sum / n).abs() < 1e-4,
            "{got} vs {}",
            sum / n
        );
        let same: f32 = ssim(&ta, &ta).unwrap().to_scalar().unwrap();
        assert!((same - 1.0).abs() < 1e-5);
    }

    #[test]
    fn loss_is_zero_for_equal_images_and_has_gradients() {
        let (_, t) = rand((2, 3, 16, 16), 3);
        let parts = loss(&t, &t, &LossWeights::default()).unwrap();
        let v: f32 = parts.total.to_scalar().unwrap();
        assert!(v.abs() < 1e-5, "{v}");
        let (_, p0) = rand((2, 3, 16, 16), 4);
        let p = Var::from_tensor(&p0).unwrap();
        let parts = loss(p.as_tensor(), &t, &LossWeights::default()).unwrap();
        assert!(parts.l1 > 0.1 && parts.ssim < 0.5 && parts.gradient > 0.1);
        let grads = parts.total.backward().unwrap();
        let g = grads.get(p.as_tensor()).unwrap();
        let n: f32 = g.abs().unwrap().sum_all().unwrap().to_scalar().unwrap();
        assert!(n > 0.0 && n.is_finite());
        // A gradient step lowers the loss.
        let stepped = (p.as_tensor() - (g * 0.5).unwrap()).unwrap();
        let after: f32 = loss(&stepped, &t, &LossWeights::default())
            .unwrap()
            .total
            .to_scalar()
            .unwrap();
        let before: f32 = parts.total.to_scalar().unwrap();
        assert!(after < before, "{after} >= {before}");
    }
}

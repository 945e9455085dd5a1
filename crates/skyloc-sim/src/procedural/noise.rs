//! Hashing, value noise with analytic derivatives and fractal sums: the
//! deterministic building blocks of the procedural scene.

/// SplitMix64 finaliser: a well-mixed 64-bit hash of `v`.
#[inline]
pub(crate) fn mix(mut v: u64) -> u64 {
    v = v.wrapping_add(0x9E37_79B9_7F4A_7C15);
    v = (v ^ (v >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    v = (v ^ (v >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    v ^ (v >> 31)
}

/// Hash of a seed, a 2D integer cell and a salt.
#[inline]
pub(crate) fn hash3(seed: u64, a: i64, b: i64, salt: u64) -> u64 {
    mix(seed
        ^ (a as u64).wrapping_mul(0xA24B_AED4_963E_E407)
        ^ (b as u64).wrapping_mul(0x9FB2_1C65_1E98_DF25)
        ^ salt.wrapping_mul(0xD6E8_FEB8_6659_FD93))
}

/// A uniform number in `[0, 1)` from a hash.
#[inline]
pub(crate) fn unit(h: u64) -> f64 {
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A small deterministic random stream (SplitMix64) for precomputation.
#[derive(Debug, Clone)]
pub(crate) struct SplitMix(pub u64);

impl SplitMix {
    /// The next 64 random bits.
    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[lo, hi)`.
    pub(crate) fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * unit(self.next_u64())
    }
}

#[inline]
fn lattice(seed: u64, ix: i64, iy: i64) -> f64 {
    unit(hash3(seed, ix, iy, 0x51)) * 2.0 - 1.0
}

/// Value noise in `[-1, 1]` at `(x, y)` (lattice units) with its gradient.
/// Quintic interpolation keeps the value a convex combination of the
/// lattice values, so the bound holds exactly.
#[inline]
pub(crate) fn value_d(seed: u64, x: f64, y: f64) -> (f64, f64, f64) {
    let (xf, yf) = (x.floor(), y.floor());
    let (fx, fy) = (x - xf, y - yf);
    let (ix, iy) = (xf as i64, yf as i64);
    let a = lattice(seed, ix, iy);
    let b = lattice(seed, ix + 1, iy);
    let c = lattice(seed, ix, iy + 1);
    let d = lattice(seed, ix + 1, iy + 1);
    let u = fx * fx * fx * (fx * (fx * 6.0 - 15.0) + 10.0);
    let v = fy * fy * fy * (fy * (fy * 6.0 - 15.0) + 10.0);
    let du = 30.0 * fx * fx * (fx - 1.0) * (fx - 1.0);
    let dv = 30.0 * fy * fy * (fy - 1.0) * (fy - 1.0);
    let k = a - b - c + d;
    let val = a + (b - a) * u + (c - a) * v + k * u * v;
    (val, du * ((b - a) + k * v), dv * ((c - a) + k * u))
}

/// Value noise in `[-1, 1]` without the gradient.
#[inline]
pub(crate) fn value(seed: u64, x: f64, y: f64) -> f64 {
    let (xf, yf) = (x.floor(), y.floor());
    let (fx, fy) = (x - xf, y - yf);
    let (ix, iy) = (xf as i64, yf as i64);
    let a = lattice(seed, ix, iy);
    let b = lattice(seed, ix + 1, iy);
    let c = lattice(seed, ix, iy + 1);
    let d = lattice(seed, ix + 1, iy + 1);
    let u = fx * fx * (3.0 - 2.0 * fx);
    let v = fy * fy * (3.0 - 2.0 * fy);
    a + (b - a) * u + (c - a) * v + (a - b - c + d) * u * v
}

/// Octave-to-octave frequency factor of the fractal sums.
const LACUNARITY: f64 = 2.03;
/// Octave-to-octave amplitude factor.
const GAIN: f64 = 0.5;

/// Fractal Brownian motion of value noise in `[-1, 1]` with its gradient
/// (per metre): `octaves` octaves, the first of wavelength `wavelength` m.
pub(crate) fn fbm_d(seed: u64, x: f64, y: f64, wavelength: f64, octaves: u32) -> (f64, f64, f64) {
    let mut f = 1.0 / wavelength;
    let mut amp = 1.0;
    let (mut s, mut gx, mut gy, mut norm) = (0.0, 0.0, 0.0, 0.0);
    for o in 0..octaves {
        let (v, dx, dy) = value_d(seed.wrapping_add(u64::from(o) * 0x1000_0001), x * f, y * f);
        s += amp * v;
        gx += amp * dx * f;
        gy += amp * dy * f;
        norm += amp;
        f *= LACUNARITY;
        amp *= GAIN;
    }
    (s / norm, gx / norm, gy / norm)
}

/// Fractal sum of value noise in `[-1, 1]` (no gradient).
pub(crate) fn fbm(seed: u64, x: f64, y: f64, wavelength: f64, octaves: u32) -> f64 {
    let mut f = 1.0 / wavelength;
    let mut amp = 1.0;
    let (mut s, mut norm) = (0.0, 0.0);
    for o in 0..octaves {
        s += amp * value(seed.wrapping_add(u64::from(o) * 0x1000_0001), x * f, y * f);
        norm += amp;
        f *= LACUNARITY;
        amp *= GAIN;
    }
    s / norm
}

/// Fine texture noise band-limited to the sampling distance `gsd`: octaves
/// whose wavelength is under two pixels are left out (their mean is 0).
pub(crate) fn texture(seed: u64, x: f64, y: f64, wavelength: f64, octaves: u32, gsd: f64) -> f64 {
    let mut wl = wavelength;
    let mut amp = 1.0;
    let (mut s, mut norm) = (0.0, 0.0);
    for o in 0..octaves {
        norm += amp;
        if wl >= 2.0 * gsd {
            s += amp
                * value(
                    seed.wrapping_add(u64::from(o) * 0x1000_0001),
                    x / wl,
                    y / wl,
                );
        }
        wl /= LACUNARITY;
        amp *= GAIN;
    }
    if norm > 0.0 { s / norm } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_bounded_and_gradient_matches_finite_differences() {
        let h = 1e-6;
        for i in 0..200 {
            let x = i as f64 * 0.731 - 40.0;
            let y = i as f64 * 0.377 + 3.0;
            let (v, dx, dy) = fbm_d(9, x, y, 7.0, 4);
            assert!((-1.0..=1.0).contains(&v));
            let nx = (fbm_d(9, x + h, y, 7.0, 4).0 - fbm_d(9, x - h, y, 7.0, 4).0) / (2.0 * h);
            let ny = (fbm_d(9, x, y + h, 7.0, 4).0 - fbm_d(9, x, y - h, 7.0, 4).0) / (2.0 * h);
            assert!((nx - dx).abs() < 1e-5, "{nx} {dx}");
            assert!((ny - dy).abs() < 1e-5, "{ny} {dy}");
            assert!((-1.0..=1.0).contains(&fbm(3, x, y, 5.0, 3)));
        }
    }
}

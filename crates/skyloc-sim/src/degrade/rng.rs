//! A tiny deterministic RNG (SplitMix64) shared by the degradations and the
//! trajectory generators, plus exact/approximate samplers.
//!
//! SplitMix64 (Steele, Lea, Flood 2014): state += 0x9E3779B97F4A7C15, output
//! = the mix of the state. Streams for rows/frames are derived with
//! [`stream_seed`], so results do not depend on thread scheduling.

use skyloc_core::rng::{SplitMix64 as Core, mix64 as mix};

/// Golden-ratio increment of SplitMix64.
const GOLDEN: u64 = Core::GAMMA;
/// Poisson means below this are sampled exactly (inversion by sequential
/// search); at or above it the normal approximation `round(N(λ, λ))`,
/// clamped at 0, is used.
pub(crate) const POISSON_EXACT_BELOW: f64 = 20.0;

/// The seed of stream `index` of purpose `tag` under the user seed `seed`.
pub(crate) fn stream_seed(seed: u64, tag: u64, index: u64) -> u64 {
    mix(mix(seed ^ mix(tag.wrapping_add(GOLDEN))).wrapping_add(index.wrapping_mul(GOLDEN)))
}

/// skyloc-core's SplitMix64 (the one implementation) with the samplers of
/// the degradations and trajectories: unbiased `below`, polar normals
/// (the second of each pair kept), Poisson draws.
#[derive(Debug, Clone)]
pub(crate) struct SplitMix64 {
    core: Core,
    spare_normal: Option<f64>,
}

impl SplitMix64 {
    /// A generator from a seed.
    pub(crate) fn new(seed: u64) -> Self {
        Self {
            core: Core::new(seed),
            spare_normal: None,
        }
    }

    /// A generator for stream `index` of purpose `tag`.
    pub(crate) fn stream(seed: u64, tag: u64, index: u64) -> Self {
        Self::new(stream_seed(seed, tag, index))
    }

    /// Next 64 random bits.
    pub(crate) fn next_u64(&mut self) -> u64 {
        self.core.next_u64()
    }

    /// Uniform in `[0, 1)` with 53 random bits.
    pub(crate) fn uniform(&mut self) -> f64 {
        self.core.uniform()
    }

    /// Uniform integer in `[0, n)` (`n > 0`), by Lemire's multiply-shift
    /// with rejection (unbiased).
    pub(crate) fn below(&mut self, n: u64) -> u64 {
        if n <= 1 {
            return 0;
        }
        let threshold = n.wrapping_neg() % n;
        loop {
            let m = u128::from(self.next_u64()) * u128::from(n);
            if (m as u64) >= threshold {
                return (m >> 64) as u64;
            }
        }
    }

    /// Standard normal, Marsaglia's polar method (both values of a pair
    /// are used).
    pub(crate) fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare_normal.take() {
            return z;
        }
        loop {
            let u = 2.0 * self.uniform() - 1.0;
            let v = 2.0 * self.uniform() - 1.0;
            let s = u * u + v * v;
            if s > 0.0 && s < 1.0 {
                let m = (-2.0 * s.ln() / s).sqrt();
                self.spare_normal = Some(v * m);
                return u * m;
            }
        }
    }

    /// Poisson sample of mean `lambda >= 0`: exact inversion below
    /// [`POISSON_EXACT_BELOW`], `max(0, round(λ + sqrt(λ) z))` above.
    pub(crate) fn poisson(&mut self, lambda: f64) -> f64 {
        if lambda.is_nan() || lambda <= 0.0 {
            return 0.0;
        }
        if lambda < POISSON_EXACT_BELOW {
            let u = self.uniform();
            let mut p = (-lambda).exp();
            let mut f = p;
            let mut k = 0.0f64;
            // The tail beyond 10 λ + 40 has probability far below 2^-53.
            let cap = 10.0 * lambda + 40.0;
            while u >= f && k < cap {
                k += 1.0;
                p *= lambda / k;
                f += p;
            }
            k
        } else {
            (lambda + lambda.sqrt() * self.normal()).round().max(0.0)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values computed independently (a Python transcription of the
    /// samplers before the generator was folded into skyloc-core).
    #[test]
    fn streams_are_unchanged() {
        assert_eq!(stream_seed(11, 22, 33), 0x14F8_4DE7_8EC2_DD81);
        let mut g = SplitMix64::stream(11, 22, 33);
        let below: Vec<u64> = (0..6).map(|_| g.below(7)).collect();
        assert_eq!(below, [3, 6, 6, 1, 3, 1]);
        let normals: Vec<u64> = (0..3).map(|_| g.normal().to_bits()).collect();
        assert_eq!(
            normals,
            [
                0x4000_67D0_7DBE_FDED,
                0x3FB7_C74B_E658_4073,
                0x3FD8_D24D_D8BA_01B3
            ]
        );
        assert_eq!(g.poisson(3.5), 2.0);
        assert_eq!(g.poisson(50.0), 48.0);
    }
}

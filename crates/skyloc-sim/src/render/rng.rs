//! A tiny deterministic random source (SplitMix64) for noise and dropout.
//!
//! Every random draw is keyed by `(seed, index)` (a pixel or ray index), so
//! results do not depend on how work is split across threads.

/// SplitMix64 increment (the golden-ratio constant).
const GOLDEN: u64 = 0x9E37_79B9_7F4A_7C15;

/// 2^-53: maps the top 53 bits of a `u64` to `[0, 1)`.
const UNIT_53: f64 = 1.0 / (1u64 << 53) as f64;

/// A SplitMix64 generator.
#[derive(Debug, Clone)]
pub(crate) struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// A generator for draw number `index` of stream `seed`.
    pub(crate) fn keyed(seed: u64, index: u64) -> Self {
        let mut g = Self {
            state: seed ^ index.wrapping_mul(GOLDEN).rotate_left(17),
        };
        // Decorrelate neighbouring keys.
        g.next_u64();
        g.state ^= index;
        g
    }

    /// The next 64 random bits.
    pub(crate) fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(GOLDEN);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`.
    pub(crate) fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * UNIT_53
    }

    /// Standard normal (Box-Muller).
    pub(crate) fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_has_unit_variance_and_is_keyed() {
        let n = 20_000;
        let xs: Vec<f64> = (0..n).map(|i| SplitMix64::keyed(3, i).normal()).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var - 1.0).abs() < 0.05, "var {var}");
        assert_eq!(
            SplitMix64::keyed(3, 5).next_u64(),
            SplitMix64::keyed(3, 5).next_u64()
        );
        assert_ne!(
            SplitMix64::keyed(3, 5).next_u64(),
            SplitMix64::keyed(4, 5).next_u64()
        );
    }
}

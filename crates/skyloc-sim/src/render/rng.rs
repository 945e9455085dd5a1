//! A tiny deterministic random source (SplitMix64) for noise and dropout.
//!
//! Every random draw is keyed by `(seed, index)` (a pixel or ray index), so
//! results do not depend on how work is split across threads.

use skyloc_core::rng::SplitMix64 as Core;

/// skyloc-core's SplitMix64 (the one implementation), keyed per draw, with
/// the renderer's Box-Muller normal (from `1 - u`, never `ln 0`).
#[derive(Debug, Clone)]
pub(crate) struct SplitMix64(Core);

impl SplitMix64 {
    /// A generator for draw number `index` of stream `seed`.
    pub(crate) fn keyed(seed: u64, index: u64) -> Self {
        let mut g = Core::new(seed ^ index.wrapping_mul(Core::GAMMA).rotate_left(17));
        // Decorrelate neighbouring keys.
        g.next_u64();
        Self(Core::new(g.state() ^ index))
    }

    /// The next 64 random bits.
    #[cfg(test)]
    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Uniform in `[0, 1)`.
    pub(crate) fn uniform(&mut self) -> f64 {
        self.0.uniform()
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

    /// Values computed independently (a Python transcription of the
    /// generator before it was folded into skyloc-core).
    #[test]
    fn the_keyed_stream_is_unchanged() {
        let mut g = SplitMix64::keyed(5, 9);
        assert_eq!(g.uniform().to_bits(), 0x3FD7_81C0_3906_29A2);
        assert_eq!(g.uniform().to_bits(), 0x3FD0_8E46_63FA_FD0C);
        assert_eq!(g.normal().to_bits(), 0x3FE3_D709_BF18_4D70);
        assert_eq!(g.normal().to_bits(), 0x3FB7_F174_8B6E_8D84);
    }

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

//! The project's seeded generator: SplitMix64 (Steele, Lea, Flood 2014),
//! tiny, fast, and the same stream on every platform, so RANSAC, sampling
//! and synthetic scenes are reproducible without a dependency.
//!
//! This is the one implementation of the generator in skyloc. Crates whose
//! shipped outputs (trained models, rendered flights) were produced with a
//! particular way of turning its bits into samples keep that derivation as
//! a thin wrapper over this type (skyloc-nn's float-scaled `below`,
//! skyloc-sim's unbiased `below`, polar normals and Poisson draws), so
//! their streams stay bit-identical; the reference values below pin them.

/// SplitMix64: 64-bit state, full period.
#[derive(Debug, Clone)]
pub struct SplitMix64(u64);

/// The golden-ratio increment of SplitMix64.
const GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;
/// Multiplier that separates stream numbers (from Vigna's MurmurHash3 mix).
const STREAM_MIX: u64 = 0xD6E8_FEB8_6659_FD93;

/// The SplitMix64 output function (a bijective 64-bit mixer, Stafford's
/// "Mix13"): what every stream applies to its state, and what derived seeds
/// (skyloc-sim's keyed streams) are hashed with.
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl SplitMix64 {
    /// The golden-ratio increment of the state.
    pub const GAMMA: u64 = GAMMA;

    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// An independent stream for (`seed`, `stream`).
    pub fn stream(seed: u64, stream: u64) -> Self {
        let mut g = Self(seed ^ stream.wrapping_mul(STREAM_MIX));
        g.next_u64();
        g
    }

    /// The generator's state (the seed of a generator continuing from here).
    pub fn state(&self) -> u64 {
        self.0
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(GAMMA);
        mix64(self.0)
    }

    /// Uniform in `[0, 1)`.
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform integer in `0..n` (multiply-shift, no modulo bias worth
    /// naming); 0 when `n` is 0.
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            return 0;
        }
        ((u128::from(self.next_u64()) * n as u128) >> 64) as usize
    }

    /// Uniform integer in `0..n` for a `u64` bound (multiply-shift, as
    /// [`below`](Self::below)); 0 when `n` is 0.
    pub fn below_u64(&mut self, n: u64) -> u64 {
        ((u128::from(self.next_u64()) * u128::from(n)) >> 64) as u64
    }

    /// Fisher-Yates shuffle (from the back, `j = below(i + 1)`).
    pub fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            let j = self.below(i + 1);
            v.swap(i, j);
        }
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(f64::MIN_POSITIVE);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_reference_stream_and_stays_in_range() {
        // First outputs of SplitMix64 seeded with 0 (the published test vector).
        let mut g = SplitMix64::new(0);
        assert_eq!(g.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(g.next_u64(), 0x6E78_9E6A_A1B9_65F4);
        let mut g = SplitMix64::stream(7, 3);
        for n in [1usize, 2, 7, 1000] {
            for _ in 0..100 {
                assert!(g.below(n) < n);
                let u = g.uniform();
                assert!((0.0..1.0).contains(&u));
            }
        }
        assert_eq!(g.below(0), 0);
    }

    /// Values computed independently (a Python transcription of the
    /// algorithm, exact integer arithmetic and IEEE doubles).
    #[test]
    fn reference_values_of_every_derivation() {
        let mut g = SplitMix64::new(0);
        assert_eq!(g.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(g.next_u64(), 0x6E78_9E6A_A1B9_65F4);
        assert_eq!(g.next_u64(), 0x06C4_5D18_8009_454F);
        let mut g = SplitMix64::stream(7, 3);
        let below: Vec<usize> = (0..8).map(|_| g.below(10)).collect();
        assert_eq!(below, [2, 3, 0, 5, 9, 6, 6, 5]);
        assert_eq!(g.uniform().to_bits(), 0x3FD8_5D08_6C4E_AA06);
        assert_eq!(g.uniform().to_bits(), 0x3FE2_A5F1_B7AF_0EFA);
        assert_eq!(g.normal().to_bits(), 0xBFAF_C72C_2CF8_9C09);
        assert_eq!(g.normal().to_bits(), 0x3FD5_D06B_4BF4_5AC6);
        let mut g = SplitMix64::new(12345);
        let below: Vec<u64> = (1..=8).map(|n| g.below_u64(n)).collect();
        assert_eq!(below, [0, 0, 0, 0, 2, 2, 0, 3]);
        let mut h = SplitMix64::new(12345);
        h.next_u64();
        assert_eq!(SplitMix64::new(h.state()).next_u64(), {
            let mut k = SplitMix64::new(12345);
            k.next_u64();
            k.next_u64()
        });
        assert_eq!(mix64(0), 0);
        // The shuffle draws below(len), below(len - 1), ... and swaps.
        let mut v: Vec<usize> = (0..8).collect();
        SplitMix64::new(12345).shuffle(&mut v);
        let mut w: Vec<usize> = (0..8).collect();
        let mut g = SplitMix64::new(12345);
        for i in (1..8).rev() {
            let j = g.below(i + 1);
            w.swap(i, j);
        }
        assert_eq!(v, w);
    }
}

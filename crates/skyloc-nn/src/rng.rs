//! The seeded generator of parameter initialisation and data sampling:
//! skyloc-core's SplitMix64 ([`skyloc_core::rng::SplitMix64`], the one
//! implementation), with the float-scaled [`below`](SplitMix64::below) the
//! shipped models were trained with (so their training streams stay
//! bit-identical).

use skyloc_core::rng::SplitMix64 as Core;

/// SplitMix64 with skyloc-nn's derivations.
#[derive(Debug, Clone)]
pub struct SplitMix64(Core);

impl SplitMix64 {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        Self(Core::new(seed))
    }

    /// An independent stream for (`seed`, `stream`) (e.g. one per epoch).
    pub fn stream(seed: u64, stream: u64) -> Self {
        Self(Core::stream(seed, stream))
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0.next_u64()
    }

    /// Uniform in `[0, 1)` (53 bits).
    pub fn uniform(&mut self) -> f64 {
        self.0.uniform()
    }

    /// Uniform integer in `0..n` by scaling a uniform double (0 when `n` is
    /// 0): the derivation the training runs of the shipped models used.
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.uniform() * n as f64) as usize % n
        }
    }

    /// Standard normal (Box-Muller).
    pub fn normal(&mut self) -> f64 {
        self.0.normal()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Values computed independently (a Python transcription of the
    /// algorithm before it was folded into skyloc-core).
    #[test]
    fn the_training_stream_is_unchanged() {
        let mut g = SplitMix64::stream(7, 3);
        let below: Vec<usize> = (0..8).map(|_| g.below(10)).collect();
        assert_eq!(below, [2, 3, 0, 5, 9, 6, 6, 5]);
        assert_eq!(g.uniform().to_bits(), 0x3FD8_5D08_6C4E_AA06);
        assert_eq!(g.uniform().to_bits(), 0x3FE2_A5F1_B7AF_0EFA);
        assert_eq!(g.normal().to_bits(), 0xBFAF_C72C_2CF8_9C09);
        assert_eq!(g.normal().to_bits(), 0x3FD5_D06B_4BF4_5AC6);
        assert_eq!(g.below(0), 0);
        assert_eq!(SplitMix64::new(0).next_u64(), 0xE220_A839_7B1D_CDAF);
    }
}

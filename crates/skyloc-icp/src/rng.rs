//! The seeded generator of RANSAC and the synthetic scenes: skyloc-core's
//! SplitMix64, the one implementation in skyloc (`uniform`, `below` and
//! `normal` are the derivations this crate always used).

pub use skyloc_core::rng::SplitMix64;

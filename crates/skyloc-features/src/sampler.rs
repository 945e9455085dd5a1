//! The mutually exclusive batch sampler for contrastive drone -> satellite
//! training (spec section 2).
//!
//! With in-batch negatives, every other satellite tile of a batch is a
//! negative for a drone frame. A batch is therefore *mutually exclusive*:
//! it never holds two pairs that share a drone frame or a tile, nor a tile
//! that is linked (as positive or semi-positive) to another drone frame of
//! the batch.
//!
//! Algorithm (deterministic): the pairs are shuffled with
//! `SplitMix64::stream(seed, epoch)` (Fisher-Yates); batches are then filled
//! greedily in that order. Each pass over the remaining pairs fills one
//! batch: a pair that conflicts with the batch being filled is deferred to a
//! later batch, keeping its relative order. A pass that cannot fill a batch
//! (the remaining pairs conflict too much) still emits it as a smaller
//! batch; batches smaller than `min_batch` are dropped and reported. Every
//! pair is used at most once per epoch, and exactly once unless dropped.

use std::collections::{BTreeMap, BTreeSet};

use skyloc_nn::rng::SplitMix64;

use crate::{Error, Result};

/// One training pair: a drone frame and its positive tile.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrainPair {
    /// Drone frame id.
    pub drone: usize,
    /// Positive satellite tile id.
    pub tile: usize,
}

/// Sampler settings.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SamplerParams {
    /// Pairs per batch (at least 1).
    pub batch_size: usize,
    /// Batches with fewer pairs are dropped (1 = keep everything).
    pub min_batch: usize,
    /// Seed of the shuffle.
    pub seed: u64,
}

impl Default for SamplerParams {
    fn default() -> Self {
        Self {
            batch_size: 32,
            min_batch: 2,
            seed: 0,
        }
    }
}

/// The batches of one epoch.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EpochPlan {
    /// Batches of indices into the sampler's pairs.
    pub batches: Vec<Vec<usize>>,
    /// Pairs not used this epoch (they only fitted in batches smaller than
    /// `min_batch`).
    pub dropped: Vec<usize>,
}

/// The mutually exclusive batch sampler.
#[derive(Debug, Clone)]
pub struct ExclusiveSampler {
    pairs: Vec<TrainPair>,
    /// Per drone frame: every tile linked to it (its positives and
    /// semi-positives, and the tiles of its pairs).
    linked: BTreeMap<usize, BTreeSet<usize>>,
    params: SamplerParams,
}

impl ExclusiveSampler {
    /// A sampler over `pairs`; `links` lists extra (drone, tile) links
    /// (semi-positives). The tile of every pair is linked to its drone.
    pub fn new(
        pairs: Vec<TrainPair>,
        links: &[(usize, usize)],
        params: SamplerParams,
    ) -> Result<Self> {
        if params.batch_size == 0 {
            return Err(Error::Param {
                name: "batch_size",
                reason: "must be at least 1".into(),
            });
        }
        if params.min_batch > params.batch_size {
            return Err(Error::Param {
                name: "min_batch",
                reason: format!(
                    "{} exceeds batch_size {}",
                    params.min_batch, params.batch_size
                ),
            });
        }
        let mut linked: BTreeMap<usize, BTreeSet<usize>> = BTreeMap::new();
        for p in &pairs {
            linked.entry(p.drone).or_default().insert(p.tile);
        }
        for &(d, t) in links {
            linked.entry(d).or_default().insert(t);
        }
        Ok(Self {
            pairs,
            linked,
            params,
        })
    }

    /// The pairs, in the order batch indices refer to.
    pub fn pairs(&self) -> &[TrainPair] {
        &self.pairs
    }

    /// Tiles linked to `drone` (empty when unknown).
    pub fn linked_tiles(&self, drone: usize) -> impl Iterator<Item = usize> + '_ {
        self.linked.get(&drone).into_iter().flatten().copied()
    }

    /// True when pairs `a` and `b` may not share a batch.
    pub fn conflicts(&self, a: usize, b: usize) -> bool {
        let (pa, pb) = (self.pairs[a], self.pairs[b]);
        let linked = |d: usize, t: usize| self.linked.get(&d).is_some_and(|s| s.contains(&t));
        pa.drone == pb.drone
            || pa.tile == pb.tile
            || linked(pa.drone, pb.tile)
            || linked(pb.drone, pa.tile)
    }

    /// The batches of epoch `epoch` (deterministic in seed and epoch).
    pub fn epoch(&self, epoch: u64) -> EpochPlan {
        let mut order: Vec<usize> = (0..self.pairs.len()).collect();
        let mut rng = SplitMix64::stream(self.params.seed, epoch);
        for i in (1..order.len()).rev() {
            let j = rng.below(i + 1);
            order.swap(i, j);
        }
        let mut batches = Vec::new();
        let mut dropped = Vec::new();
        let mut remaining = order;
        while !remaining.is_empty() {
            let mut batch = Vec::with_capacity(self.params.batch_size);
            let mut drones = BTreeSet::new();
            let mut tiles = BTreeSet::new();
            let mut banned_tiles = BTreeSet::new(); // linked to a drone of the batch
            let mut deferred = Vec::with_capacity(remaining.len());
            for &idx in &remaining {
                let p = self.pairs[idx];
                let fits = batch.len() < self.params.batch_size
                    && !drones.contains(&p.drone)
                    && !banned_tiles.contains(&p.tile)
                    && !tiles.contains(&p.tile)
                    && !self.linked_tiles(p.drone).any(|t| tiles.contains(&t));
                if fits {
                    batch.push(idx);
                    drones.insert(p.drone);
                    tiles.insert(p.tile);
                    banned_tiles.extend(self.linked_tiles(p.drone));
                } else {
                    deferred.push(idx);
                }
            }
            if batch.len() >= self.params.min_batch {
                batches.push(batch);
            } else {
                dropped.extend(batch);
            }
            remaining = deferred;
        }
        EpochPlan { batches, dropped }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A random instance: drones see a few tiles each, with shared tiles.
    fn instance(seed: u64, drones: usize, tiles: usize) -> (Vec<TrainPair>, Vec<(usize, usize)>) {
        let mut rng = SplitMix64::new(seed);
        let mut pairs = Vec::new();
        let mut links = Vec::new();
        for d in 0..drones {
            let positives = 1 + rng.below(2);
            for _ in 0..positives {
                pairs.push(TrainPair {
                    drone: d,
                    tile: rng.below(tiles),
                });
            }
            for _ in 0..rng.below(3) {
                links.push((d, rng.below(tiles)));
            }
        }
        pairs.dedup();
        (pairs, links)
    }

    /// Independent check of the invariant, pair by pair, from the raw lists.
    fn check_batch(pairs: &[TrainPair], links: &[(usize, usize)], batch: &[usize]) {
        let linked = |d: usize, t: usize| {
            pairs.iter().any(|p| p.drone == d && p.tile == t) || links.contains(&(d, t))
        };
        for (x, &a) in batch.iter().enumerate() {
            for &b in &batch[x + 1..] {
                let (pa, pb) = (pairs[a], pairs[b]);
                assert_ne!(pa.drone, pb.drone, "drone shared in {batch:?}");
                assert_ne!(pa.tile, pb.tile, "tile shared in {batch:?}");
                assert!(
                    !linked(pa.drone, pb.tile),
                    "{pa:?} linked to tile of {pb:?}"
                );
                assert!(
                    !linked(pb.drone, pa.tile),
                    "{pb:?} linked to tile of {pa:?}"
                );
            }
        }
    }

    #[test]
    fn property_batches_are_mutually_exclusive_and_cover_every_pair() {
        for case in 0..60u64 {
            let drones = 5 + (case as usize * 7) % 60;
            let tiles = 3 + (case as usize * 13) % 90;
            let (pairs, links) = instance(case, drones, tiles);
            let bs = 1 + (case as usize) % 9;
            let params = SamplerParams {
                batch_size: bs,
                min_batch: 1 + (case as usize % 2).min(bs - 1),
                seed: case,
            };
            let s = ExclusiveSampler::new(pairs.clone(), &links, params.clone()).unwrap();
            for epoch in 0..2 {
                let plan = s.epoch(epoch);
                let mut seen = vec![0usize; pairs.len()];
                for b in &plan.batches {
                    assert!(b.len() <= bs && b.len() >= params.min_batch);
                    check_batch(&pairs, &links, b);
                    for &i in b {
                        seen[i] += 1;
                    }
                }
                for &i in &plan.dropped {
                    seen[i] += 1;
                }
                assert!(seen.iter().all(|&c| c == 1), "case {case}: {seen:?}");
                if params.min_batch == 1 {
                    assert!(plan.dropped.is_empty());
                }
            }
        }
    }

    #[test]
    fn deterministic_per_seed_and_epoch() {
        let (pairs, links) = instance(3, 40, 200);
        let p = SamplerParams {
            batch_size: 8,
            min_batch: 1,
            seed: 11,
        };
        let a = ExclusiveSampler::new(pairs.clone(), &links, p.clone()).unwrap();
        let b = ExclusiveSampler::new(pairs.clone(), &links, p.clone()).unwrap();
        assert_eq!(a.epoch(0), b.epoch(0));
        assert_ne!(a.epoch(0), a.epoch(1));
        let c = ExclusiveSampler::new(pairs, &links, SamplerParams { seed: 12, ..p }).unwrap();
        assert_ne!(a.epoch(0), c.epoch(0));
    }

    #[test]
    fn sparse_instance_fills_full_batches() {
        // Disjoint drones and tiles: every batch but the last is full.
        let pairs: Vec<TrainPair> = (0..50)
            .map(|i| TrainPair {
                drone: i,
                tile: 100 + i,
            })
            .collect();
        let s = ExclusiveSampler::new(
            pairs,
            &[],
            SamplerParams {
                batch_size: 8,
                min_batch: 1,
                seed: 1,
            },
        )
        .unwrap();
        let plan = s.epoch(0);
        assert_eq!(plan.batches.len(), 7);
        assert!(plan.batches[..6].iter().all(|b| b.len() == 8));
        assert_eq!(plan.batches[6].len(), 2);
    }

    #[test]
    fn semi_positive_link_separates_pairs() {
        // Drone 0 is linked to tile 11, the positive of drone 1: never together.
        let pairs = vec![
            TrainPair { drone: 0, tile: 10 },
            TrainPair { drone: 1, tile: 11 },
            TrainPair { drone: 2, tile: 12 },
        ];
        let s = ExclusiveSampler::new(
            pairs,
            &[(0, 11)],
            SamplerParams {
                batch_size: 3,
                min_batch: 1,
                seed: 0,
            },
        )
        .unwrap();
        assert!(s.conflicts(0, 1));
        assert!(!s.conflicts(0, 2));
        for e in 0..10 {
            let plan = s.epoch(e);
            assert_eq!(plan.batches.len(), 2);
            for b in &plan.batches {
                assert!(!(b.contains(&0) && b.contains(&1)));
            }
        }
    }

    #[test]
    fn bad_params_are_rejected() {
        assert!(
            ExclusiveSampler::new(
                vec![],
                &[],
                SamplerParams {
                    batch_size: 0,
                    min_batch: 0,
                    seed: 0
                }
            )
            .is_err()
        );
        assert!(
            ExclusiveSampler::new(
                vec![],
                &[],
                SamplerParams {
                    batch_size: 2,
                    min_batch: 3,
                    seed: 0
                }
            )
            .is_err()
        );
        let s = ExclusiveSampler::new(vec![], &[], SamplerParams::default()).unwrap();
        assert!(s.epoch(0).batches.is_empty());
    }
}

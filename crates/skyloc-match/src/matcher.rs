//! Descriptor matching: nearest neighbours by dot product of unit
//! descriptors, Lowe's ratio test, and an optional mutual check.

use crate::sift::Features;
use crate::{Error, Result};
use rayon::prelude::*;

/// Settings of [`match_features`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MatchParams {
    /// Keep a match when its distance is below `ratio` times the second
    /// nearest's (Lowe: 0.8). 1 disables the test.
    pub ratio: f32,
    /// Keep only matches that are each other's nearest neighbour.
    pub mutual: bool,
    /// Largest descriptor distance kept (unit descriptors: 0 to 2; 2
    /// disables).
    pub max_distance: f32,
}

impl Default for MatchParams {
    fn default() -> Self {
        Self {
            ratio: 0.8,
            mutual: true,
            max_distance: 2.0,
        }
    }
}

/// A correspondence between keypoint `query` of the first set and `train`
/// of the second.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Match {
    /// Index in the first (frame) feature set.
    pub query: usize,
    /// Index in the second (map) feature set.
    pub train: usize,
    /// Descriptor distance (Euclidean on unit descriptors).
    pub distance: f32,
    /// Nearest over second-nearest distance (1 when there is no second).
    pub ratio: f32,
}

/// The two most similar candidates of one query seen so far (dot products
/// of unit descriptors) and the index of the best: what the ratio test
/// reads. Shared by the exhaustive and the guided matcher.
#[derive(Debug, Clone, Copy)]
pub(crate) struct BestTwo {
    index: usize,
    best: f32,
    second: f32,
}

impl BestTwo {
    /// No candidate yet.
    pub(crate) const NONE: Self = Self {
        index: usize::MAX,
        best: f32::NEG_INFINITY,
        second: f32::NEG_INFINITY,
    };

    /// Offers candidate `j` with similarity `d`.
    #[inline]
    pub(crate) fn offer(&mut self, j: usize, d: f32) {
        if d > self.best {
            self.second = self.best;
            self.best = d;
            self.index = j;
        } else if d > self.second {
            self.second = d;
        }
    }

    /// The match of query `query` when there is a candidate, it passes
    /// Lowe's ratio test (nearest below `ratio` x second-nearest distance;
    /// passed when there is no second) and lies within `max_distance`.
    pub(crate) fn ratio_match(&self, query: usize, ratio: f32, max_distance: f32) -> Option<Match> {
        if self.index == usize::MAX {
            return None;
        }
        let d1 = distance_from_dot(self.best);
        let d2 = if self.second.is_finite() {
            distance_from_dot(self.second)
        } else {
            f32::INFINITY
        };
        if (d2.is_finite() && d1 >= ratio * d2) || d1 > max_distance {
            return None;
        }
        Some(Match {
            query,
            train: self.index,
            distance: d1,
            ratio: if d2.is_finite() && d2 > 0.0 {
                d1 / d2
            } else {
                1.0
            },
        })
    }
}

/// Dot product of two descriptors.
#[inline]
pub(crate) fn dot(a: &[f32], b: &[f32]) -> f32 {
    // Eight partial sums let the compiler vectorise without reassociation.
    let mut acc = [0.0f32; 8];
    for (ca, cb) in a.chunks_exact(8).zip(b.chunks_exact(8)) {
        for k in 0..8 {
            acc[k] += ca[k] * cb[k];
        }
    }
    let tail = a.len() - a.len() % 8;
    let rest: f32 = a[tail..]
        .iter()
        .zip(&b[tail.min(b.len())..])
        .map(|(x, y)| x * y)
        .sum();
    acc.iter().sum::<f32>() + rest
}

#[inline]
fn distance_from_dot(d: f32) -> f32 {
    (2.0 - 2.0 * d).max(0.0).sqrt()
}

/// The best two dot products (and the best index) of each row of `a`
/// against the allowed columns of `b`.
fn two_nearest(
    a: &Features,
    b: &Features,
    allowed: &(dyn Fn(usize, usize) -> bool + Sync),
) -> Vec<BestTwo> {
    (0..a.len())
        .into_par_iter()
        .map(|i| {
            let da = a.descriptor(i);
            let mut top = BestTwo::NONE;
            for j in 0..b.len() {
                if allowed(i, j) {
                    top.offer(j, dot(da, b.descriptor(j)));
                }
            }
            top
        })
        .collect()
}

/// Match `frame` against `map`: each frame keypoint's nearest map keypoint,
/// kept when it passes the ratio test (and, with `mutual`, when the frame
/// keypoint is also the map keypoint's nearest). Sorted by frame index.
pub fn match_features(
    frame: &Features,
    map: &Features,
    params: &MatchParams,
) -> Result<Vec<Match>> {
    match_features_guided(frame, map, params, &|_, _| true)
}

/// [`match_features`] where only pairs with `allowed(frame_index,
/// map_index)` are compared (a prior's search radius, a heading window).
pub fn match_features_guided(
    frame: &Features,
    map: &Features,
    params: &MatchParams,
    allowed: &(dyn Fn(usize, usize) -> bool + Sync),
) -> Result<Vec<Match>> {
    if !(params.ratio > 0.0 && params.ratio <= 1.0 && params.max_distance > 0.0) {
        return Err(Error::input(format!(
            "match parameters out of range: ratio {} (0-1], max_distance {} (> 0)",
            params.ratio, params.max_distance
        )));
    }
    if !frame.is_empty() && !map.is_empty() && frame.dim() != map.dim() {
        return Err(Error::input(format!(
            "descriptors of different lengths: {} on the frame, {} on the map (one detector for both)",
            frame.dim(),
            map.dim()
        )));
    }
    let forward = two_nearest(frame, map, allowed);
    let backward = if params.mutual {
        let transposed = |j: usize, i: usize| allowed(i, j);
        Some(two_nearest(map, frame, &transposed))
    } else {
        None
    };
    let out = forward
        .iter()
        .enumerate()
        .filter_map(|(i, top)| top.ratio_match(i, params.ratio, params.max_distance))
        .filter(|m| {
            backward
                .as_ref()
                .is_none_or(|back| back[m.train].index == m.query)
        })
        .collect();
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sift::{DESCRIPTOR_LEN, Keypoint};

    fn features(descs: &[[f32; 2]]) -> Features {
        features_of_len(descs, DESCRIPTOR_LEN)
    }

    fn features_of_len(descs: &[[f32; 2]], len: usize) -> Features {
        let mut f = Features::default();
        for d in descs {
            let n = (d[0] * d[0] + d[1] * d[1]).sqrt();
            let mut v = vec![0.0f32; len];
            v[0] = d[0] / n;
            v[1] = d[1] / n;
            f.descriptors.extend(v);
            f.keypoints.push(Keypoint {
                x: 0.0,
                y: 0.0,
                scale: 1.0,
                angle: 0.0,
                response: 1.0,
            });
        }
        f
    }

    #[test]
    fn ratio_and_mutual_checks_filter_ambiguous_matches() {
        let a = features(&[[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]);
        let b = features(&[[1.0, 0.02], [0.02, 1.0], [-0.02, 1.0]]);
        let p = MatchParams::default();
        let m = match_features(&a, &b, &p).unwrap();
        // a0 -> b0 clearly; a1 ties between b1 and b2, a2 between b0 and
        // b1: the ratio test drops both.
        assert_eq!(m.len(), 1);
        assert_eq!((m[0].query, m[0].train), (0, 0));
        let guided = match_features_guided(&a, &b, &p, &|_, j| j != 0).unwrap();
        assert!(guided.iter().all(|x| x.train != 0));
        assert!(
            match_features(
                &a,
                &b,
                &MatchParams {
                    ratio: 0.0,
                    ..p.clone()
                }
            )
            .is_err()
        );
        // Two frame keypoints near one map keypoint: only its nearest is
        // mutual.
        let a = features(&[[1.0, 0.0], [1.0, 0.1]]);
        let b = features(&[[1.0, 0.05]]);
        let m = match_features(&a, &b, &p).unwrap();
        assert_eq!(m.len(), 1);
        assert_eq!(m[0].query, 1);
        let all = match_features(&a, &b, &MatchParams { mutual: false, ..p }).unwrap();
        assert_eq!(all.len(), 2);
    }

    #[test]
    fn any_descriptor_length_matches_alike_and_lengths_must_agree() {
        let (qa, qb) = (
            [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]],
            [[1.0, 0.02], [0.02, 1.0], [-0.02, 1.0]],
        );
        let p = MatchParams::default();
        let want = match_features(&features(&qa), &features(&qb), &p).unwrap();
        // Lengths that are not a multiple of the 8-wide dot product.
        for len in [2, 3, 13, 256] {
            let (a, b) = (features_of_len(&qa, len), features_of_len(&qb, len));
            assert_eq!(a.dim(), len);
            assert_eq!(match_features(&a, &b, &p).unwrap(), want, "{len}");
        }
        let (a, b) = (features_of_len(&qa, 64), features_of_len(&qb, 128));
        let err = match_features(&a, &b, &p).unwrap_err().to_string();
        assert!(err.contains("64") && err.contains("128"), "{err}");
    }
}

//! A 3-D KD-tree over `f64` points, built once and queried many times.
//!
//! * Built by median splits along the axis of largest extent, with small
//!   leaf buckets; the points are stored in tree order (spatially coherent,
//!   which is what makes queries cache-friendly).
//! * Queries: bounded nearest neighbour ([`KdTree::nearest`]), bounded
//!   k nearest ([`KdTree::knn`]) and radius search ([`KdTree::radius`]).
//!   Every query takes a maximum distance so that far-away queries return
//!   quickly (the situation of low-overlap registration).
//! * Non-finite points are not indexed.
//! * Deterministic: equal inputs give equal trees and equal answers; ties
//!   in distance go to the point met first in the fixed traversal order.

/// Points per leaf bucket.
const LEAF_SIZE: usize = 8;

/// `dim` value marking a leaf node.
const LEAF: u32 = 3;

/// Below this many points in a subtree the two halves are built serially.
const PARALLEL_BUILD_MIN: usize = 32_768;

#[derive(Debug, Clone, Copy)]
struct Node {
    /// Split value (inner nodes).
    split: f64,
    /// Split axis, or [`LEAF`].
    dim: u32,
    /// Inner: left child; leaf: first point (tree order).
    a: u32,
    /// Inner: right child; leaf: one past the last point.
    b: u32,
}

/// One neighbour found by a query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbor {
    /// Index of the point in the slice given to [`KdTree::build`].
    pub index: usize,
    /// Squared Euclidean distance to the query.
    pub dist_sq: f64,
}

/// A KD-tree over 3-D points (see the [module docs](self)).
#[derive(Debug, Clone)]
pub struct KdTree {
    /// Points in tree order.
    points: Vec<[f64; 3]>,
    /// `index[i]`: position in the input slice of tree-order point `i`.
    index: Vec<u32>,
    nodes: Vec<Node>,
}

#[inline(always)]
fn dist_sq(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    let dz = a[2] - b[2];
    dx * dx + dy * dy + dz * dz
}

/// Build the subtree over `idx` (positions into `pts`), appending nodes to
/// `nodes` with indices relative to `base` (the position of `idx[0]` in the
/// full tree-order array). Returns the root's node index.
fn build_rec(pts: &[[f64; 3]], idx: &mut [u32], base: u32, nodes: &mut Vec<Node>) -> u32 {
    let me = nodes.len() as u32;
    let n = idx.len();
    if n <= LEAF_SIZE {
        nodes.push(Node {
            split: 0.0,
            dim: LEAF,
            a: base,
            b: base + n as u32,
        });
        return me;
    }
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for &i in idx.iter() {
        let p = &pts[i as usize];
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let ext = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    let dim = if ext[0] >= ext[1] && ext[0] >= ext[2] {
        0
    } else if ext[1] >= ext[2] {
        1
    } else {
        2
    };
    if ext[dim] <= 0.0 {
        // All points equal: one (possibly big) leaf.
        nodes.push(Node {
            split: 0.0,
            dim: LEAF,
            a: base,
            b: base + n as u32,
        });
        return me;
    }
    let mid = n / 2;
    idx.select_nth_unstable_by(mid, |&x, &y| {
        pts[x as usize][dim]
            .total_cmp(&pts[y as usize][dim])
            .then(x.cmp(&y))
    });
    let split = pts[idx[mid] as usize][dim];
    nodes.push(Node {
        split,
        dim: dim as u32,
        a: 0,
        b: 0,
    });
    let (left_idx, right_idx) = idx.split_at_mut(mid);
    if n >= PARALLEL_BUILD_MIN {
        let (mut ln, mut rn) = (Vec::new(), Vec::new());
        rayon::join(
            || build_rec(pts, left_idx, base, &mut ln),
            || build_rec(pts, right_idx, base + mid as u32, &mut rn),
        );
        // Splice the two subtrees in a fixed order, shifting child links.
        let l_off = nodes.len() as u32;
        let r_off = l_off + ln.len() as u32;
        for (mut node, off) in ln
            .into_iter()
            .map(|x| (x, l_off))
            .chain(rn.into_iter().map(|x| (x, r_off)))
        {
            if node.dim != LEAF {
                node.a += off;
                node.b += off;
            }
            nodes.push(node);
        }
        nodes[me as usize].a = l_off;
        nodes[me as usize].b = r_off;
    } else {
        let l = build_rec(pts, left_idx, base, nodes);
        let r = build_rec(pts, right_idx, base + mid as u32, nodes);
        nodes[me as usize].a = l;
        nodes[me as usize].b = r;
    }
    me
}

impl KdTree {
    /// Build a tree over the finite points of `points` (others are skipped;
    /// query results still use indices into `points`).
    ///
    /// At most `u32::MAX - 1` points are indexed; further points are
    /// ignored.
    pub fn build(points: &[[f64; 3]]) -> Self {
        let limit = (u32::MAX - 1) as usize;
        let mut idx: Vec<u32> = points
            .iter()
            .take(limit)
            .enumerate()
            .filter(|(_, p)| p.iter().all(|v| v.is_finite()))
            .map(|(i, _)| i as u32)
            .collect();
        let mut nodes = Vec::with_capacity(2 * idx.len() / LEAF_SIZE + 1);
        if !idx.is_empty() {
            build_rec(points, &mut idx, 0, &mut nodes);
        }
        let tree_points = idx.iter().map(|&i| points[i as usize]).collect();
        Self {
            points: tree_points,
            index: idx,
            nodes,
        }
    }

    /// Number of indexed points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when no point is indexed.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The indexed points in tree order (spatially coherent).
    pub fn points_in_tree_order(&self) -> &[[f64; 3]] {
        &self.points
    }

    /// For each tree-order position, the index into the slice given to
    /// [`build`](Self::build).
    pub fn original_indices(&self) -> &[u32] {
        &self.index
    }

    /// The nearest indexed point strictly closer than `max_dist`, or `None`.
    pub fn nearest(&self, q: [f64; 3], max_dist: f64) -> Option<Neighbor> {
        self.nearest_pos(&q, max_dist * max_dist)
            .map(|(pos, d)| Neighbor {
                index: self.index[pos] as usize,
                dist_sq: d,
            })
    }

    /// Like [`nearest`](Self::nearest) but with a squared bound and
    /// returning the tree-order position (for attribute arrays kept in tree
    /// order).
    #[inline]
    pub(crate) fn nearest_pos(&self, q: &[f64; 3], max_dist_sq: f64) -> Option<(usize, f64)> {
        if self.nodes.is_empty() || !(max_dist_sq > 0.0) || !q.iter().all(|v| v.is_finite()) {
            return None;
        }
        let mut best = (max_dist_sq, u32::MAX);
        let mut off = [0.0; 3];
        self.nearest_rec(0, q, &mut off, 0.0, &mut best);
        (best.1 != u32::MAX).then_some((best.1 as usize, best.0))
    }

    /// [`nearest_pos`](Self::nearest_pos) seeded with a candidate (a
    /// tree-order position, e.g. last iteration's match): its distance
    /// bounds the search from the start, which prunes most of the tree when
    /// the query moved little. Returns the same point as an unseeded search
    /// except on exact distance ties, where the hint wins.
    #[inline]
    pub(crate) fn nearest_pos_hinted(
        &self,
        q: &[f64; 3],
        max_dist_sq: f64,
        hint: u32,
    ) -> Option<(usize, f64)> {
        if self.nodes.is_empty() || !(max_dist_sq > 0.0) || !q.iter().all(|v| v.is_finite()) {
            return None;
        }
        let mut best = (max_dist_sq, u32::MAX);
        if let Some(p) = self.points.get(hint as usize) {
            let d = dist_sq(p, q);
            if d < max_dist_sq {
                best = (d, hint);
            }
        }
        let mut off = [0.0; 3];
        self.nearest_rec(0, q, &mut off, 0.0, &mut best);
        (best.1 != u32::MAX).then_some((best.1 as usize, best.0))
    }

    fn nearest_rec(
        &self,
        node: usize,
        q: &[f64; 3],
        off: &mut [f64; 3],
        rd: f64,
        best: &mut (f64, u32),
    ) {
        let n = self.nodes[node];
        if n.dim == LEAF {
            for i in n.a..n.b {
                let d = dist_sq(&self.points[i as usize], q);
                if d < best.0 {
                    *best = (d, i);
                }
            }
            return;
        }
        let d = n.dim as usize;
        let diff = q[d] - n.split;
        let (near, far) = if diff < 0.0 { (n.a, n.b) } else { (n.b, n.a) };
        self.nearest_rec(near as usize, q, off, rd, best);
        let old = off[d];
        let rd_far = rd - old * old + diff * diff;
        if rd_far < best.0 {
            off[d] = diff;
            self.nearest_rec(far as usize, q, off, rd_far, best);
            off[d] = old;
        }
    }

    /// The `k` nearest indexed points strictly closer than `max_dist`
    /// (`f64::INFINITY` for unbounded), nearest first.
    pub fn knn(&self, q: [f64; 3], k: usize, max_dist: f64) -> Vec<Neighbor> {
        let mut out = Vec::with_capacity(k);
        self.knn_pos(&q, k, max_dist * max_dist, &mut out);
        out.into_iter()
            .map(|(pos, d)| Neighbor {
                index: self.index[pos as usize] as usize,
                dist_sq: d,
            })
            .collect()
    }

    /// k-NN into `out` as `(tree-order position, squared distance)`,
    /// nearest first.
    pub(crate) fn knn_pos(
        &self,
        q: &[f64; 3],
        k: usize,
        max_dist_sq: f64,
        out: &mut Vec<(u32, f64)>,
    ) {
        out.clear();
        if self.nodes.is_empty()
            || k == 0
            || !(max_dist_sq > 0.0)
            || !q.iter().all(|v| v.is_finite())
        {
            return;
        }
        let mut off = [0.0; 3];
        self.knn_rec(0, q, k, max_dist_sq, &mut off, 0.0, out);
    }

    #[allow(clippy::too_many_arguments)]
    fn knn_rec(
        &self,
        node: usize,
        q: &[f64; 3],
        k: usize,
        bound: f64,
        off: &mut [f64; 3],
        rd: f64,
        out: &mut Vec<(u32, f64)>,
    ) {
        let worst = |out: &Vec<(u32, f64)>| {
            if out.len() < k {
                bound
            } else {
                out.last().map_or(bound, |x| x.1)
            }
        };
        let n = self.nodes[node];
        if n.dim == LEAF {
            for i in n.a..n.b {
                let d = dist_sq(&self.points[i as usize], q);
                if d < worst(out) {
                    // Insert keeping ascending order (stable for ties).
                    let pos = out.partition_point(|x| x.1 <= d);
                    if out.len() == k {
                        out.pop();
                    }
                    out.insert(pos, (i, d));
                }
            }
            return;
        }
        let d = n.dim as usize;
        let diff = q[d] - n.split;
        let (near, far) = if diff < 0.0 { (n.a, n.b) } else { (n.b, n.a) };
        self.knn_rec(near as usize, q, k, bound, off, rd, out);
        let old = off[d];
        let rd_far = rd - old * old + diff * diff;
        if rd_far < worst(out) {
            off[d] = diff;
            self.knn_rec(far as usize, q, k, bound, off, rd_far, out);
            off[d] = old;
        }
    }

    /// Every indexed point strictly closer than `radius`, sorted by
    /// distance (ties by index).
    pub fn radius(&self, q: [f64; 3], radius: f64) -> Vec<Neighbor> {
        let mut out = Vec::new();
        self.radius_pos(&q, radius * radius, &mut out);
        let mut v: Vec<Neighbor> = out
            .into_iter()
            .map(|(pos, d)| Neighbor {
                index: self.index[pos as usize] as usize,
                dist_sq: d,
            })
            .collect();
        v.sort_by(|a, b| a.dist_sq.total_cmp(&b.dist_sq).then(a.index.cmp(&b.index)));
        v
    }

    /// Radius search into `out` as `(tree-order position, squared
    /// distance)`, in traversal order.
    pub(crate) fn radius_pos(&self, q: &[f64; 3], r_sq: f64, out: &mut Vec<(u32, f64)>) {
        out.clear();
        if self.nodes.is_empty() || !(r_sq > 0.0) || !q.iter().all(|v| v.is_finite()) {
            return;
        }
        let mut off = [0.0; 3];
        self.radius_rec(0, q, r_sq, &mut off, 0.0, out);
    }

    fn radius_rec(
        &self,
        node: usize,
        q: &[f64; 3],
        r_sq: f64,
        off: &mut [f64; 3],
        rd: f64,
        out: &mut Vec<(u32, f64)>,
    ) {
        let n = self.nodes[node];
        if n.dim == LEAF {
            for i in n.a..n.b {
                let d = dist_sq(&self.points[i as usize], q);
                if d < r_sq {
                    out.push((i, d));
                }
            }
            return;
        }
        let d = n.dim as usize;
        let diff = q[d] - n.split;
        let (near, far) = if diff < 0.0 { (n.a, n.b) } else { (n.b, n.a) };
        self.radius_rec(near as usize, q, r_sq, off, rd, out);
        let old = off[d];
        let rd_far = rd - old * old + diff * diff;
        if rd_far < r_sq {
            off[d] = diff;
            self.radius_rec(far as usize, q, r_sq, off, rd_far, out);
            off[d] = old;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg_points(n: usize, seed: u64) -> Vec<[f64; 3]> {
        let mut rng = crate::rng::SplitMix64::new(seed);
        (0..n)
            .map(|_| [rng.uniform(), rng.uniform(), rng.uniform() * 0.1])
            .collect()
    }

    fn brute_knn(pts: &[[f64; 3]], q: [f64; 3], k: usize, r: f64) -> Vec<(usize, f64)> {
        let mut v: Vec<(usize, f64)> = pts
            .iter()
            .enumerate()
            .map(|(i, p)| (i, dist_sq(p, &q)))
            .filter(|x| x.1 < r * r)
            .collect();
        v.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        v.truncate(k);
        v
    }

    #[test]
    fn nearest_knn_radius_match_brute_force() {
        let pts = lcg_points(3000, 1);
        let tree = KdTree::build(&pts);
        assert_eq!(tree.len(), 3000);
        let qs = lcg_points(200, 2);
        for q in qs {
            let bf = brute_knn(&pts, q, 10, 0.2);
            let got = tree.knn(q, 10, 0.2);
            assert_eq!(got.len(), bf.len());
            for (g, b) in got.iter().zip(&bf) {
                assert!((g.dist_sq - b.1).abs() < 1e-15);
            }
            let nn = tree.nearest(q, 0.2);
            match bf.first() {
                Some(b) => {
                    let nn = nn.unwrap();
                    assert!((nn.dist_sq - b.1).abs() < 1e-15);
                }
                None => assert!(nn.is_none()),
            }
            let rad = tree.radius(q, 0.05);
            let bf_r = brute_knn(&pts, q, usize::MAX, 0.05);
            assert_eq!(rad.len(), bf_r.len());
            for (g, b) in rad.iter().zip(&bf_r) {
                assert_eq!(g.index, b.0);
            }
        }
    }

    #[test]
    fn bounded_query_returns_none_far_away() {
        let pts = lcg_points(100, 3);
        let tree = KdTree::build(&pts);
        assert!(tree.nearest([10.0, 10.0, 10.0], 1.0).is_none());
        assert!(tree.nearest([10.0, 10.0, 10.0], f64::INFINITY).is_some());
        assert!(tree.knn([10.0, 10.0, 10.0], 5, 1.0).is_empty());
    }

    #[test]
    fn skips_non_finite_and_handles_duplicates_and_empty() {
        let mut pts = vec![[1.0, 2.0, 3.0]; 50];
        pts.push([f64::NAN, 0.0, 0.0]);
        pts.push([f64::INFINITY, 0.0, 0.0]);
        let tree = KdTree::build(&pts);
        assert_eq!(tree.len(), 50);
        let nn = tree.nearest([1.0, 2.0, 3.1], 1.0).unwrap();
        assert!(nn.index < 50);
        assert_eq!(tree.knn([1.0, 2.0, 3.0], 60, 1.0).len(), 50);
        assert!(tree.nearest([f64::NAN, 0.0, 0.0], 1.0).is_none());
        let empty = KdTree::build(&[]);
        assert!(empty.is_empty());
        assert!(empty.nearest([0.0; 3], 1.0).is_none());
        assert!(empty.knn([0.0; 3], 3, 1.0).is_empty());
    }

    #[test]
    fn parallel_build_is_deterministic() {
        let pts = lcg_points(70_000, 4);
        let a = KdTree::build(&pts);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let b = pool.install(|| KdTree::build(&pts));
        assert_eq!(a.index, b.index);
        assert_eq!(a.nodes.len(), b.nodes.len());
        let q = [0.5, 0.5, 0.05];
        assert_eq!(a.knn(q, 7, 1.0), b.knn(q, 7, 1.0));
        let bf = brute_knn(&pts, q, 7, 1.0);
        let got = a.knn(q, 7, 1.0);
        for (g, b) in got.iter().zip(&bf) {
            assert!((g.dist_sq - b.1).abs() < 1e-15);
        }
    }
}

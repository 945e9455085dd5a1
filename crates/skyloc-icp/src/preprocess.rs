//! Cleaning, voxel-grid downsampling, Morton ordering, and normal /
//! covariance estimation from k nearest neighbours.

use crate::kdtree::KdTree;
use crate::{Error, Result};
use rayon::prelude::*;

/// Bits per axis of a Morton (Z-order) code (3 x 21 = 63 bits).
const MORTON_BITS: u32 = 21;

/// Largest number of cells per axis a Morton code can hold.
const MORTON_CELLS: f64 = (1u64 << MORTON_BITS) as f64;

/// Fewest neighbours from which a normal / covariance is estimated; points
/// with fewer get no normal (zero vector) and an identity covariance.
pub const MIN_NEIGHBORS_FOR_NORMAL: usize = 3;

/// Default regularisation of GICP covariances: eigenvalues `(1, 1, eps)`
/// (Segal et al. 2009, "plane-to-plane").
pub const DEFAULT_COVARIANCE_EPSILON: f64 = 1e-3;

/// Points per parallel work item of the per-point estimators.
const CHUNK: usize = 256;

/// True when every coordinate is finite.
#[inline]
pub fn is_finite_point(p: &[f64; 3]) -> bool {
    p.iter().all(|v| v.is_finite())
}

/// The usable points of `points`: non-finite points (NaN, ±inf) are
/// dropped, and with `drop_exact_zero` also points at exactly `(0, 0, 0)`
/// (the "invalid return" marker of many LiDAR drivers). Returns the kept
/// points (in input order) and the number dropped.
pub fn sanitize(points: &[[f64; 3]], drop_exact_zero: bool) -> (Vec<[f64; 3]>, usize) {
    let kept: Vec<[f64; 3]> = points
        .iter()
        .filter(|p| is_finite_point(p) && !(drop_exact_zero && **p == [0.0; 3]))
        .copied()
        .collect();
    let dropped = points.len() - kept.len();
    (kept, dropped)
}

/// Interleave the low 21 bits of `v` with two zero bits between each.
#[inline]
fn spread_bits(v: u64) -> u64 {
    let mut x = v & 0x1F_FFFF;
    x = (x | (x << 32)) & 0x1F_0000_0000_FFFF;
    x = (x | (x << 16)) & 0x1F_0000_FF00_00FF;
    x = (x | (x << 8)) & 0x100F_00F0_0F00_F00F;
    x = (x | (x << 4)) & 0x10C3_0C30_C30C_30C3;
    x = (x | (x << 2)) & 0x1249_2492_4924_9249;
    x
}

/// Morton code of integer cell coordinates (each clamped to 21 bits).
#[inline]
fn morton3(ix: u64, iy: u64, iz: u64) -> u64 {
    spread_bits(ix) | (spread_bits(iy) << 1) | (spread_bits(iz) << 2)
}

/// The permutation that sorts the finite points of `points` along a Morton
/// (Z-order) curve over their bounding box; non-finite points go last.
/// Ties keep input order, so the result is deterministic.
pub fn morton_order(points: &[[f64; 3]]) -> Vec<usize> {
    let Some(b) = skyloc_core::pointcloud::Bounds::of(points) else {
        return (0..points.len()).collect();
    };
    let size = b.size();
    let ext = size[0].max(size[1]).max(size[2]);
    let cell = if ext > 0.0 {
        ext / (MORTON_CELLS - 1.0)
    } else {
        1.0
    };
    let mut keyed: Vec<(u64, usize)> = points
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            if !is_finite_point(p) {
                return (u64::MAX, i);
            }
            let c = |k: usize| (((p[k] - b.min[k]) / cell) as u64).min((1 << MORTON_BITS) - 1);
            (morton3(c(0), c(1), c(2)), i)
        })
        .collect();
    keyed.par_sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// Sort `points` in place along a Morton curve (see [`morton_order`]).
pub fn morton_sort(points: &mut Vec<[f64; 3]>) {
    let order = morton_order(points);
    *points = order.into_iter().map(|i| points[i]).collect();
}

/// Voxel-grid downsampling: one point per occupied cubic voxel of edge
/// `voxel`, the centroid of the voxel's points.
///
/// Voxels are anchored at the bounding-box minimum of the finite points;
/// non-finite points are ignored. Deterministic: the output is sorted by
/// voxel key (the Morton code of the voxel's integer coordinates, then the
/// coordinates themselves), so it is also spatially coherent, and each
/// centroid is summed in input order.
///
/// Errors when `voxel` is not finite and positive.
pub fn voxel_downsample(points: &[[f64; 3]], voxel: f64) -> Result<Vec<[f64; 3]>> {
    if !(voxel.is_finite() && voxel > 0.0) {
        return Err(Error::param(format!(
            "voxel size must be finite and positive, got {voxel}"
        )));
    }
    let Some(b) = skyloc_core::pointcloud::Bounds::of(points) else {
        return Ok(Vec::new());
    };
    let cells = |k: usize| ((b.max[k] - b.min[k]) / voxel).floor();
    if (0..3).any(|k| !(cells(k) < i64::MAX as f64 / 4.0)) {
        return Err(Error::param(format!(
            "voxel size {voxel} is too small for the cloud extent"
        )));
    }
    if (0..3).all(|k| cells(k) < MORTON_CELLS) {
        Ok(voxel_downsample_hashed(points, voxel, b.min))
    } else {
        Ok(voxel_downsample_sorted(points, voxel, b.min))
    }
}

/// [`voxel_downsample`] for any extent: every point is keyed by (Morton
/// code, voxel coordinates, index) and sorted; beyond 2^21 voxels per axis
/// the codes clamp and the coordinates break their ties.
fn voxel_downsample_sorted(points: &[[f64; 3]], voxel: f64, min: [f64; 3]) -> Vec<[f64; 3]> {
    // (morton, ix, iy, iz, input index)
    let mut keyed: Vec<(u64, i64, i64, i64, usize)> = points
        .par_iter()
        .enumerate()
        .filter(|(_, p)| is_finite_point(p))
        .map(|(i, p)| {
            let c = |k: usize| ((p[k] - min[k]) / voxel).floor() as i64;
            let (x, y, z) = (c(0), c(1), c(2));
            let m = |v: i64| (v as u64).min((1 << MORTON_BITS) - 1);
            (morton3(m(x), m(y), m(z)), x, y, z, i)
        })
        .collect();
    keyed.par_sort_unstable();
    let mut out = Vec::new();
    let mut start = 0;
    while start < keyed.len() {
        let key = &keyed[start];
        let mut end = start;
        let mut sum = [0.0; 3];
        while end < keyed.len()
            && keyed[end].1 == key.1
            && keyed[end].2 == key.2
            && keyed[end].3 == key.3
        {
            let p = points[keyed[end].4];
            for k in 0..3 {
                sum[k] += p[k];
            }
            end += 1;
        }
        let n = (end - start) as f64;
        out.push([sum[0] / n, sum[1] / n, sum[2] / n]);
        start = end;
    }
    out
}

/// Fibonacci-hashing `Hasher` for Morton keys (the std SipHash costs more
/// than the rest of the downsampling).
#[derive(Default, Clone, Copy)]
struct MortonHasher(u64);

impl std::hash::Hasher for MortonHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0.rotate_left(8) ^ u64::from(b)).wrapping_mul(FIB_HASH);
        }
    }

    fn write_u64(&mut self, v: u64) {
        self.0 = v.wrapping_mul(FIB_HASH).rotate_left(FIB_ROTATE);
    }
}

/// Voxel code -> index of its accumulator.
type VoxelSlots =
    std::collections::HashMap<u64, usize, std::hash::BuildHasherDefault<MortonHasher>>;

/// 2^64 / golden ratio.
const FIB_HASH: u64 = 0x9E37_79B9_7F4A_7C15;
/// Moves the well-mixed high bits down, where the table indexes.
const FIB_ROTATE: u32 = 29;

/// [`voxel_downsample`] when every voxel has its own Morton code: one
/// sequential pass accumulates each voxel's sum in input order (a hash map
/// keyed by the code), then the voxels are sorted by code. The output is
/// the same as sorting every point by (code, index), without the sort of N
/// keys.
fn voxel_downsample_hashed(points: &[[f64; 3]], voxel: f64, min: [f64; 3]) -> Vec<[f64; 3]> {
    let mut slot: VoxelSlots = Default::default();
    let mut acc: Vec<(u64, [f64; 3], u64)> = Vec::new();
    for p in points.iter().filter(|p| is_finite_point(p)) {
        let c = |k: usize| (((p[k] - min[k]) / voxel).floor() as i64) as u64;
        let key = morton3(c(0), c(1), c(2));
        let i = *slot.entry(key).or_insert_with(|| {
            acc.push((key, [0.0; 3], 0));
            acc.len() - 1
        });
        if let Some(a) = acc.get_mut(i) {
            for (s, v) in a.1.iter_mut().zip(p) {
                *s += v;
            }
            a.2 += 1;
        }
    }
    acc.sort_unstable_by_key(|a| a.0);
    acc.into_iter()
        .map(|(_, sum, n)| {
            let n = n as f64;
            [sum[0] / n, sum[1] / n, sum[2] / n]
        })
        .collect()
}

/// Eigenvalues of a symmetric 3 x 3 matrix, ascending (closed form).
fn sym_eigenvalues(a: &[[f64; 3]; 3]) -> [f64; 3] {
    let p1 = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
    let q = (a[0][0] + a[1][1] + a[2][2]) / 3.0;
    if p1 == 0.0 {
        let mut d = [a[0][0], a[1][1], a[2][2]];
        d.sort_by(f64::total_cmp);
        return d;
    }
    let p2 = (a[0][0] - q).powi(2) + (a[1][1] - q).powi(2) + (a[2][2] - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    let b = |i: usize, j: usize| (a[i][j] - if i == j { q } else { 0.0 }) / p;
    let det = b(0, 0) * (b(1, 1) * b(2, 2) - b(1, 2) * b(2, 1))
        - b(0, 1) * (b(1, 0) * b(2, 2) - b(1, 2) * b(2, 0))
        + b(0, 2) * (b(1, 0) * b(2, 1) - b(1, 1) * b(2, 0));
    let r = (det / 2.0).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    let e_max = q + 2.0 * p * phi.cos();
    let e_min = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
    let e_mid = 3.0 * q - e_max - e_min;
    [e_min, e_mid, e_max]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn norm_sq(a: [f64; 3]) -> f64 {
    a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
}

/// Unit eigenvector of the smallest eigenvalue of a symmetric 3 x 3
/// matrix, or `None` when it is not unique (e.g. all points equal).
pub(crate) fn smallest_eigenvector(a: &[[f64; 3]; 3]) -> Option<[f64; 3]> {
    let ev = sym_eigenvalues(a);
    let scale = ev[2].abs();
    if !(scale > 0.0) || !scale.is_finite() {
        return None;
    }
    // Closed form: cross products of the rows of (A - λ I).
    if (ev[1] - ev[0]) > 1e-6 * scale {
        let l = ev[0];
        let r0 = [a[0][0] - l, a[0][1], a[0][2]];
        let r1 = [a[1][0], a[1][1] - l, a[1][2]];
        let r2 = [a[2][0], a[2][1], a[2][2] - l];
        let cands = [cross(r0, r1), cross(r0, r2), cross(r1, r2)];
        let mut best = cands[0];
        for c in cands {
            if norm_sq(c) > norm_sq(best) {
                best = c;
            }
        }
        let n2 = norm_sq(best);
        if n2 > 1e-20 * scale * scale * scale * scale {
            let n = n2.sqrt();
            return Some([best[0] / n, best[1] / n, best[2] / n]);
        }
    }
    // Near-repeated smallest eigenvalue: iterative solver.
    let m = nalgebra::Matrix3::from_fn(|i, j| a[i][j]);
    let eig = m.symmetric_eigen();
    let mut imin = 0;
    for i in 1..3 {
        if eig.eigenvalues[i] < eig.eigenvalues[imin] {
            imin = i;
        }
    }
    let (e_sorted0, e_sorted1) = {
        let mut e = [eig.eigenvalues[0], eig.eigenvalues[1], eig.eigenvalues[2]];
        e.sort_by(f64::total_cmp);
        (e[0], e[1])
    };
    if (e_sorted1 - e_sorted0) <= 1e-12 * scale {
        return None;
    }
    let v = eig.eigenvectors.column(imin);
    Some([v[0], v[1], v[2]])
}

/// Per-point local shape from k neighbours, in tree order.
#[derive(Debug, Clone, Default)]
pub(crate) struct LocalShapes {
    /// Unit normals (zero where not estimable), sign: `n_z >= 0`, then
    /// `n_y >= 0`, then `n_x >= 0` (a deterministic choice; ICP does not
    /// use the orientation).
    pub normals: Vec<[f64; 3]>,
    /// Regularised covariances `I - (1 - eps) n nᵀ` (identity where no
    /// normal).
    pub covariances: Vec<[[f64; 3]; 3]>,
}

/// A normal and a covariance.
type Shape = ([f64; 3], [[f64; 3]; 3]);

/// Normal and regularised covariance of one neighbourhood.
fn shape_of(pts: &[[f64; 3]], nb: &[(u32, f64)], eps: f64) -> Shape {
    let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    if nb.len() < MIN_NEIGHBORS_FOR_NORMAL {
        return ([0.0; 3], identity);
    }
    let mut mean = [0.0; 3];
    for &(i, _) in nb {
        let p = pts[i as usize];
        for k in 0..3 {
            mean[k] += p[k];
        }
    }
    let inv = 1.0 / nb.len() as f64;
    mean = mean.map(|v| v * inv);
    let mut c = [[0.0; 3]; 3];
    for &(i, _) in nb {
        let p = pts[i as usize];
        let d = [p[0] - mean[0], p[1] - mean[1], p[2] - mean[2]];
        for r in 0..3 {
            for s in r..3 {
                c[r][s] += d[r] * d[s];
            }
        }
    }
    c[1][0] = c[0][1];
    c[2][0] = c[0][2];
    c[2][1] = c[1][2];
    let Some(mut n) = smallest_eigenvector(&c) else {
        return ([0.0; 3], identity);
    };
    let flip = if n[2] != 0.0 {
        n[2] < 0.0
    } else if n[1] != 0.0 {
        n[1] < 0.0
    } else {
        n[0] < 0.0
    };
    if flip {
        n = n.map(|v| -v);
    }
    let mut cov = identity;
    for r in 0..3 {
        for s in 0..3 {
            cov[r][s] -= (1.0 - eps) * n[r] * n[s];
        }
    }
    (n, cov)
}

/// Normals and covariances of every tree point from its `k` nearest
/// neighbours (itself included), in tree order; parallel, deterministic.
pub(crate) fn local_shapes(tree: &KdTree, k: usize, eps: f64, max_dist_sq: f64) -> LocalShapes {
    let pts = tree.points_in_tree_order();
    let per_chunk: Vec<Vec<Shape>> = pts
        .par_chunks(CHUNK)
        .map(|chunk| {
            let mut nb = Vec::with_capacity(k);
            chunk
                .iter()
                .map(|q| {
                    tree.knn_pos(q, k, max_dist_sq, &mut nb);
                    shape_of(pts, &nb, eps)
                })
                .collect()
        })
        .collect();
    let mut out = LocalShapes {
        normals: Vec::with_capacity(pts.len()),
        covariances: Vec::with_capacity(pts.len()),
    };
    for (n, c) in per_chunk.into_iter().flatten() {
        out.normals.push(n);
        out.covariances.push(c);
    }
    out
}

/// Unit normals of `points` (input order) from their `k` nearest
/// neighbours; `[0, 0, 0]` where fewer than [`MIN_NEIGHBORS_FOR_NORMAL`]
/// neighbours exist, the neighbourhood has no unique plane, or the point is
/// not finite. Orientation: `n_z >= 0` (then `n_y`, then `n_x`).
pub fn estimate_normals(points: &[[f64; 3]], k: usize) -> Vec<[f64; 3]> {
    let tree = KdTree::build(points);
    let shapes = local_shapes(&tree, k, DEFAULT_COVARIANCE_EPSILON, f64::INFINITY);
    let mut out = vec![[0.0; 3]; points.len()];
    for (pos, &orig) in tree.original_indices().iter().enumerate() {
        out[orig as usize] = shapes.normals[pos];
    }
    out
}

/// GICP covariances of `points` (input order) from their `k` nearest
/// neighbours, regularised to eigenvalues `(1, 1, epsilon)` along the local
/// plane and its normal (Segal et al.); identity where no plane is
/// estimable.
pub fn estimate_covariances(points: &[[f64; 3]], k: usize, epsilon: f64) -> Vec<[[f64; 3]; 3]> {
    let tree = KdTree::build(points);
    let shapes = local_shapes(&tree, k, epsilon, f64::INFINITY);
    let identity = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    let mut out = vec![identity; points.len()];
    for (pos, &orig) in tree.original_indices().iter().enumerate() {
        out[orig as usize] = shapes.covariances[pos];
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sanitize_drops_nan_inf_and_optionally_zero() {
        let pts = [
            [1.0, 2.0, 3.0],
            [f64::NAN, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [f64::NEG_INFINITY, 1.0, 1.0],
        ];
        assert_eq!(sanitize(&pts, false), (vec![[1.0, 2.0, 3.0], [0.0; 3]], 2));
        assert_eq!(sanitize(&pts, true), (vec![[1.0, 2.0, 3.0]], 3));
    }

    #[test]
    fn voxel_hashing_equals_the_sort_bit_for_bit() {
        for seed in 1..4 {
            let pts = crate::synthetic::scene(20_000, 0.01, seed);
            let b = skyloc_core::pointcloud::Bounds::of(&pts).unwrap();
            for v in [0.05, 0.3, 2.0] {
                let h = voxel_downsample_hashed(&pts, v, b.min);
                let s = voxel_downsample_sorted(&pts, v, b.min);
                assert_eq!(h, s, "seed {seed}, voxel {v}");
                assert_eq!(voxel_downsample(&pts, v).unwrap(), h);
            }
        }
    }

    #[test]
    fn voxel_centroids_sorted_and_deterministic() {
        let pts = vec![
            [0.1, 0.1, 0.1],
            [0.3, 0.3, 0.3],
            [1.5, 0.2, 0.2],
            [f64::NAN, 0.0, 0.0],
            [1.7, 0.4, 0.2],
            [0.2, 0.2, 0.2],
        ];
        let v = voxel_downsample(&pts, 1.0).unwrap();
        assert_eq!(v.len(), 2);
        assert!((v[0][0] - 0.2).abs() < 1e-12 && (v[0][1] - 0.2).abs() < 1e-12);
        assert!((v[1][0] - 1.6).abs() < 1e-12 && (v[1][1] - 0.3).abs() < 1e-12);
        let mut rev = pts.clone();
        rev.reverse();
        let v2 = voxel_downsample(&rev, 1.0).unwrap();
        assert_eq!(v2.len(), 2);
        assert!((v2[1][0] - 1.6).abs() < 1e-12);
        assert!(voxel_downsample(&pts, 0.0).is_err());
        assert!(voxel_downsample(&pts, f64::NAN).is_err());
        assert!(voxel_downsample(&[], 1.0).unwrap().is_empty());
        assert!(voxel_downsample(&[[0.0, 0.0, 0.0], [1e300, 0.0, 0.0]], 1e-300).is_err());
    }

    #[test]
    fn morton_order_is_a_permutation() {
        let pts: Vec<[f64; 3]> = (0..100)
            .map(|i| [(i * 37 % 100) as f64, (i * 11 % 7) as f64, 0.0])
            .chain([[f64::NAN, 0.0, 0.0]])
            .collect();
        let mut o = morton_order(&pts);
        assert_eq!(*o.last().unwrap(), 100);
        o.sort();
        assert_eq!(o, (0..101).collect::<Vec<_>>());
    }

    #[test]
    fn plane_normals_and_covariances() {
        // A tilted plane z = 0.5 x.
        let pts: Vec<[f64; 3]> = (0..400)
            .map(|i| {
                let x = (i % 20) as f64 * 0.1;
                let y = (i / 20) as f64 * 0.1;
                [x, y, 0.5 * x]
            })
            .collect();
        let normals = estimate_normals(&pts, 10);
        let e = (1.0f64 + 0.25).sqrt();
        for n in &normals {
            assert!((n[0] + 0.5 / e).abs() < 1e-9, "{n:?}");
            assert!(n[1].abs() < 1e-9 && (n[2] - 1.0 / e).abs() < 1e-9);
        }
        let covs = estimate_covariances(&pts, 10, 1e-3);
        let c = covs[0];
        let nv = normals[0];
        // C n = eps n
        for r in 0..3 {
            let cn: f64 = (0..3).map(|s| c[r][s] * nv[s]).sum();
            assert!((cn - 1e-3 * nv[r]).abs() < 1e-9);
        }
    }

    #[test]
    fn degenerate_neighbourhoods_get_no_normal() {
        let pts = vec![[1.0, 1.0, 1.0]; 10];
        assert!(estimate_normals(&pts, 5).iter().all(|n| *n == [0.0; 3]));
        let two = [[0.0; 3], [1.0, 0.0, 0.0]];
        assert!(estimate_normals(&two, 5).iter().all(|n| *n == [0.0; 3]));
    }

    #[test]
    fn eigenvalues_closed_form() {
        let a = [[2.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 5.0]];
        let e = sym_eigenvalues(&a);
        assert!(
            (e[0] - 1.0).abs() < 1e-12 && (e[1] - 3.0).abs() < 1e-12 && (e[2] - 5.0).abs() < 1e-12
        );
        let v = smallest_eigenvector(&a).unwrap();
        assert!((v[0].abs() - 0.5f64.sqrt()).abs() < 1e-12 && (v[0] + v[1]).abs() < 1e-12);
    }
}

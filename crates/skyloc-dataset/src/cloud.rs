//! Per-frame point clouds (spec-dataset section 7): frustum crop,
//! deterministic sampling to a fixed size, unit-sphere normalisation.
//!
//! - [`frustum_crop`] keeps the points whose horizontal and vertical angles
//!   from the optical axis are within half the field of view and whose
//!   distance to the camera is at most `max_range` (the reference: 2000 for
//!   photogrammetric clouds, 5000 for simulated LiDAR). The output is either
//!   the offsets from the camera position in world axes (the reference's
//!   choice, [`CropFrame::WorldOffset`]) or camera-frame coordinates
//!   ([`CropFrame::Camera`]). Input order and every attribute are kept.
//! - [`sample`] returns exactly `n` points, deterministically from a seed:
//!   farthest-point sampling or voxel-stratified sampling. The reference
//!   loader draws 2048 random points at every call (even at test time);
//!   ours is repeatable and draws with replacement only when the cloud has
//!   fewer than `n` points.
//! - [`normalize_unit_sphere`] subtracts the centroid and divides by the
//!   largest norm.

use crate::{Error, Result};
use rayon::prelude::*;
use skyloc_core::camera::Intrinsics;
use skyloc_core::pointcloud::PointCloud;
use skyloc_core::pose::Pose;
use skyloc_core::rng::SplitMix64;
use std::collections::HashSet;

/// Reference crop range for photogrammetric clouds (cloud units, metres).
pub const MAX_RANGE_PHOTOGRAMMETRY: f64 = 2000.0;
/// Reference crop range for simulated LiDAR clouds.
pub const MAX_RANGE_SIMULATED_LIDAR: f64 = 5000.0;
/// Default number of points per sample (the MMGEO paper's 4096).
pub const DEFAULT_SAMPLE_SIZE: usize = 4096;
/// Default seed of [`SampleParams`].
pub const DEFAULT_SAMPLE_SEED: u64 = 0x5EED_C10D;
/// Default largest input of farthest-point sampling before the voxel
/// pre-reduction (see [`SampleParams::fps_max_input`]).
pub const DEFAULT_FPS_MAX_INPUT: usize = 65_536;
/// Points per parallel chunk of the crop (fixed, so output is independent
/// of the thread count).
const CROP_CHUNK: usize = 16_384;
/// Bisection steps of the voxel-size search of stratified sampling.
const VOXEL_SEARCH_STEPS: usize = 16;

/// The frame of the cropped points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum CropFrame {
    /// `p - C`: offsets from the camera centre `C`, in world axes (the
    /// reference's output).
    #[default]
    WorldOffset,
    /// Camera-frame coordinates `R p + t` (x right, y down, z forward).
    Camera,
}

/// Parameters of [`frustum_crop`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CropParams {
    /// Largest distance from the camera centre kept (cloud units).
    pub max_range: f64,
    /// Full horizontal and vertical field of view in degrees; `None` takes
    /// them from the intrinsics ([`Intrinsics::hfov_deg`] and
    /// [`Intrinsics::vfov_deg`]). The test is symmetric about the optical
    /// axis (`|angle| <= fov / 2`), as the reference's.
    pub fov_deg: Option<[f64; 2]>,
    /// Frame of the output points.
    pub frame: CropFrame,
}

impl Default for CropParams {
    fn default() -> Self {
        Self {
            max_range: MAX_RANGE_PHOTOGRAMMETRY,
            fov_deg: None,
            frame: CropFrame::WorldOffset,
        }
    }
}

impl CropParams {
    /// The reference parameters for simulated LiDAR (range 5000).
    pub fn simulated_lidar() -> Self {
        Self {
            max_range: MAX_RANGE_SIMULATED_LIDAR,
            ..Self::default()
        }
    }
}

/// Crop `cloud` to the camera frustum (spec-dataset section 7).
///
/// A point `p` with camera-frame coordinates `q = R p + t` is kept when
/// `|atan2(q.x, q.z)| <= hfov/2`, `|atan2(q.y, q.z)| <= vfov/2` and
/// `|q| <= max_range` (so only points in front of the camera, since half
/// FoVs are below 90 degrees). Non-finite points are dropped. Order and
/// attributes are kept; the work is parallel in fixed chunks, so the result
/// does not depend on the thread count.
pub fn frustum_crop(
    cloud: &PointCloud,
    pose: &Pose,
    k: &Intrinsics,
    params: &CropParams,
) -> Result<PointCloud> {
    cloud.validate()?;
    let [hfov, vfov] = params.fov_deg.unwrap_or([k.hfov_deg(), k.vfov_deg()]);
    let fov_ok = |f: f64| f.is_finite() && f > 0.0 && f < 180.0;
    if !fov_ok(hfov) || !fov_ok(vfov) {
        return Err(Error::params(format!(
            "frustum crop: fields of view must be in (0, 180) degrees, got {hfov} x {vfov}"
        )));
    }
    if params.max_range.is_nan() || params.max_range <= 0.0 {
        return Err(Error::params(format!(
            "frustum crop: max_range must be positive, got {}",
            params.max_range
        )));
    }
    let half_h = (hfov / 2.0).to_radians();
    let half_v = (vfov / 2.0).to_radians();
    let r = pose.rotation_matrix();
    let t = pose.translation;
    let c = pose.camera_center();
    let max_range = params.max_range;
    let to_cam = |p: &[f64; 3]| -> [f64; 3] {
        let mut q = [0.0; 3];
        for (i, qi) in q.iter_mut().enumerate() {
            *qi = r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2] + t[i];
        }
        q
    };
    let keep: Vec<usize> = cloud
        .positions
        .par_chunks(CROP_CHUNK)
        .enumerate()
        .map(|(ci, chunk)| {
            let base = ci * CROP_CHUNK;
            chunk
                .iter()
                .enumerate()
                .filter_map(|(j, p)| {
                    if !p.iter().all(|v| v.is_finite()) {
                        return None;
                    }
                    let q = to_cam(p);
                    let range = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]).sqrt();
                    let inside = range <= max_range
                        && q[0].atan2(q[2]).abs() <= half_h
                        && q[1].atan2(q[2]).abs() <= half_v;
                    inside.then_some(base + j)
                })
                .collect::<Vec<_>>()
        })
        .collect::<Vec<_>>()
        .concat();
    let mut out = gather(cloud, &keep);
    match params.frame {
        CropFrame::WorldOffset => {
            for p in &mut out.positions {
                *p = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
            }
        }
        CropFrame::Camera => {
            for p in &mut out.positions {
                *p = to_cam(p);
            }
        }
    }
    Ok(out)
}

/// The points of `cloud` at `indices` (repeats allowed), with every
/// attribute and the CRS. Indices must be in range (callers guarantee it).
fn gather(cloud: &PointCloud, indices: &[usize]) -> PointCloud {
    fn pick<T: Copy>(v: &[T], idx: &[usize]) -> Vec<T> {
        idx.iter().filter_map(|&i| v.get(i).copied()).collect()
    }
    PointCloud {
        positions: pick(&cloud.positions, indices),
        colors: cloud.colors.as_deref().map(|v| pick(v, indices)),
        intensity: cloud.intensity.as_deref().map(|v| pick(v, indices)),
        normals: cloud.normals.as_deref().map(|v| pick(v, indices)),
        classification: cloud.classification.as_deref().map(|v| pick(v, indices)),
        crs: cloud.crs.clone(),
    }
}

/// How [`sample`] chooses points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum SampleMethod {
    /// Farthest-point sampling: start at a seeded index, then repeatedly add
    /// the point farthest from the chosen set (ties: lowest index).
    #[default]
    FarthestPoint,
    /// Voxel-stratified sampling: the largest voxel size giving at least
    /// `n` occupied voxels is found by bisection; voxels are visited in a
    /// seeded order, taking a seeded random point of each, round after round
    /// (round two only when there are fewer voxels than `n`).
    Stratified,
}

/// Parameters of [`sample`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SampleParams {
    /// Number of output points.
    pub n: usize,
    /// Sampling method.
    pub method: SampleMethod,
    /// Seed of every random choice.
    pub seed: u64,
    /// Farthest-point sampling costs `O(N * n)`: a cloud with more than
    /// `fps_max_input` points is first reduced to that many by
    /// [`SampleMethod::Stratified`] (same seed), then sampled.
    pub fps_max_input: usize,
}

impl Default for SampleParams {
    fn default() -> Self {
        Self {
            n: DEFAULT_SAMPLE_SIZE,
            method: SampleMethod::FarthestPoint,
            seed: DEFAULT_SAMPLE_SEED,
            fps_max_input: DEFAULT_FPS_MAX_INPUT,
        }
    }
}

/// Sample exactly `params.n` points of `cloud` (attributes kept),
/// deterministically for a given seed.
///
/// Only finite points are candidates. When there are at least `n` of them,
/// no point is repeated. When there are fewer (`m < n`), every point is
/// taken once, in input order, followed by `n - m` repeats: the indices of
/// a seeded permutation of the `m` points, cycled as often as needed.
/// An empty cloud (or one with no finite point) is an error.
pub fn sample(cloud: &PointCloud, params: &SampleParams) -> Result<PointCloud> {
    cloud.validate()?;
    if params.n == 0 {
        return Err(Error::params("sample: n must be at least 1"));
    }
    let finite: Vec<usize> = (0..cloud.len())
        .filter(|&i| cloud.positions[i].iter().all(|v| v.is_finite()))
        .collect();
    if finite.is_empty() {
        return Err(Error::params("sample: the cloud has no finite point"));
    }
    let n = params.n;
    let mut rng = SplitMix64::new(params.seed);
    let chosen: Vec<usize> = if finite.len() <= n {
        let mut idx = finite.clone();
        let mut perm = finite.clone();
        rng.shuffle(&mut perm);
        idx.extend(perm.iter().cycle().take(n - finite.len()));
        idx
    } else {
        let pts: Vec<[f64; 3]> = finite.iter().map(|&i| cloud.positions[i]).collect();
        let local = match params.method {
            SampleMethod::Stratified => stratified(&pts, n, &mut rng),
            SampleMethod::FarthestPoint => {
                if pts.len() > params.fps_max_input.max(n) {
                    let pre = stratified(&pts, params.fps_max_input.max(n), &mut rng);
                    let sub: Vec<[f64; 3]> = pre.iter().map(|&i| pts[i]).collect();
                    farthest_point(&sub, n, &mut rng)
                        .into_iter()
                        .map(|j| pre[j])
                        .collect()
                } else {
                    farthest_point(&pts, n, &mut rng)
                }
            }
        };
        local.into_iter().map(|j| finite[j]).collect()
    };
    Ok(gather(cloud, &chosen))
}

/// Farthest-point sampling of `n <= pts.len()` indices.
fn farthest_point(pts: &[[f64; 3]], n: usize, rng: &mut SplitMix64) -> Vec<usize> {
    let m = pts.len();
    let xs: Vec<f64> = pts.iter().map(|p| p[0]).collect();
    let ys: Vec<f64> = pts.iter().map(|p| p[1]).collect();
    let zs: Vec<f64> = pts.iter().map(|p| p[2]).collect();
    let mut min_d = vec![f64::INFINITY; m];
    let mut out = Vec::with_capacity(n);
    let mut cur = rng.below(m);
    for _ in 0..n {
        out.push(cur);
        let (cx, cy, cz) = (xs[cur], ys[cur], zs[cur]);
        let mut best = 0usize;
        let mut best_d = f64::NEG_INFINITY;
        for (i, md) in min_d.iter_mut().enumerate() {
            let dx = xs[i] - cx;
            let dy = ys[i] - cy;
            let dz = zs[i] - cz;
            let d = dx * dx + dy * dy + dz * dz;
            if d < *md {
                *md = d;
            }
            if *md > best_d {
                best_d = *md;
                best = i;
            }
        }
        cur = best;
    }
    out
}

/// Voxel key of a point for voxel size `h` relative to `origin`.
fn voxel_key(p: &[f64; 3], origin: &[f64; 3], h: f64) -> [i64; 3] {
    [
        ((p[0] - origin[0]) / h).floor() as i64,
        ((p[1] - origin[1]) / h).floor() as i64,
        ((p[2] - origin[2]) / h).floor() as i64,
    ]
}

fn occupied_voxels(pts: &[[f64; 3]], origin: &[f64; 3], h: f64) -> usize {
    let set: HashSet<[i64; 3]> = pts.iter().map(|p| voxel_key(p, origin, h)).collect();
    set.len()
}

/// Voxel-stratified sampling of `n < pts.len()` distinct indices.
fn stratified(pts: &[[f64; 3]], n: usize, rng: &mut SplitMix64) -> Vec<usize> {
    let mut origin = [f64::INFINITY; 3];
    let mut maxc = [f64::NEG_INFINITY; 3];
    for p in pts {
        for k in 0..3 {
            origin[k] = origin[k].min(p[k]);
            maxc[k] = maxc[k].max(p[k]);
        }
    }
    let extent = (0..3).map(|k| maxc[k] - origin[k]).fold(0.0, f64::max);
    // Largest voxel size with at least n occupied voxels: bisection on a
    // log scale between extent * 1e-9 (at least n unless points coincide)
    // and 2 * extent (one voxel).
    let mut h = 0.0;
    if extent > 0.0 {
        let (mut lo, mut hi) = ((extent * 1e-9).ln(), (2.0 * extent).ln());
        if occupied_voxels(pts, &origin, lo.exp()) >= n {
            for _ in 0..VOXEL_SEARCH_STEPS {
                let mid = 0.5 * (lo + hi);
                if occupied_voxels(pts, &origin, mid.exp()) >= n {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
        }
        h = lo.exp();
    }
    // Group point indices by voxel, in sorted key order.
    let mut keyed: Vec<([i64; 3], usize)> = if h > 0.0 {
        pts.iter()
            .enumerate()
            .map(|(i, p)| (voxel_key(p, &origin, h), i))
            .collect()
    } else {
        (0..pts.len()).map(|i| ([0; 3], i)).collect()
    };
    keyed.sort_unstable();
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut last: Option<[i64; 3]> = None;
    for (key, i) in keyed {
        if last != Some(key) {
            groups.push(Vec::new());
            last = Some(key);
        }
        if let Some(g) = groups.last_mut() {
            g.push(i);
        }
    }
    for g in &mut groups {
        rng.shuffle(g);
    }
    rng.shuffle(&mut groups);
    let mut out = Vec::with_capacity(n);
    let mut round = 0;
    while out.len() < n {
        let before = out.len();
        for g in &groups {
            if let Some(&i) = g.get(round) {
                out.push(i);
                if out.len() == n {
                    break;
                }
            }
        }
        if out.len() == before {
            break;
        }
        round += 1;
    }
    out
}

/// Subtract the centroid and divide by the largest norm, so that the points
/// fit the unit sphere with at least one on it. Returns `(centroid, scale)`
/// with `original = normalised * scale + centroid`. An empty cloud returns
/// `([0; 3], 0)`; when every point equals the centroid the scale is 0 and
/// nothing is divided.
pub fn normalize_unit_sphere(cloud: &mut PointCloud) -> ([f64; 3], f64) {
    let n = cloud.positions.len();
    if n == 0 {
        return ([0.0; 3], 0.0);
    }
    let mut c = [0.0; 3];
    for p in &cloud.positions {
        for k in 0..3 {
            c[k] += p[k];
        }
    }
    for v in &mut c {
        *v /= n as f64;
    }
    let mut scale: f64 = 0.0;
    for p in &mut cloud.positions {
        for k in 0..3 {
            p[k] -= c[k];
        }
        scale = scale.max((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt());
    }
    if scale > 0.0 {
        for p in &mut cloud.positions {
            for v in p.iter_mut() {
                *v /= scale;
            }
        }
    }
    (c, scale)
}

#[cfg(test)]
mod tests {
    use super::*;
    use skyloc_core::pose::Quat;

    fn grid_cloud() -> PointCloud {
        let mut pts = Vec::new();
        for i in -20..=20 {
            for j in -20..=20 {
                pts.push([f64::from(i) * 5.0, f64::from(j) * 5.0, 0.0]);
            }
        }
        let n = pts.len();
        let mut c = PointCloud::from_positions(pts);
        c.intensity = Some((0..n).map(|i| i as f32).collect());
        c
    }

    /// Camera at (3, -4, 100) looking straight down, image x = world x,
    /// image y = world -y.
    fn nadir_pose() -> Pose {
        // R rows: x_cam = x, y_cam = -y, z_cam = -z (rotation by pi about x).
        let q = Quat::from_axis_and_angle([1.0, 0.0, 0.0], std::f64::consts::PI).unwrap();
        Pose::from_rotation_and_center(q, [3.0, -4.0, 100.0])
    }

    #[test]
    fn crop_matches_brute_force_angles() {
        let cloud = grid_cloud();
        let pose = nadir_pose();
        let k = Intrinsics::from_fov_hv(640, 480, 60.0, 40.0).unwrap();
        let params = CropParams {
            max_range: 110.0,
            ..CropParams::default()
        };
        let out = frustum_crop(&cloud, &pose, &k, &params).unwrap();
        // Independent: camera looks along -z; horizontal angle from the
        // world x offset, vertical from world y offset, both over height.
        let mut expected = Vec::new();
        for (i, p) in cloud.positions.iter().enumerate() {
            let (dx, dy, dz) = (p[0] - 3.0, p[1] + 4.0, 100.0 - p[2]);
            let ah = (dx / dz).atan().to_degrees().abs();
            let av = (dy / dz).atan().to_degrees().abs();
            let r = (dx * dx + dy * dy + dz * dz).sqrt();
            if ah <= 30.0 + 1e-9 && av <= 20.0 + 1e-9 && r <= 110.0 {
                expected.push(i);
            }
        }
        assert!(expected.len() > 50 && expected.len() < cloud.len());
        let kept: Vec<usize> = out
            .intensity
            .as_ref()
            .unwrap()
            .iter()
            .map(|&v| v as usize)
            .collect();
        assert_eq!(kept, expected);
        for (o, &i) in out.positions.iter().zip(&expected) {
            let p = cloud.positions[i];
            assert!((o[0] - (p[0] - 3.0)).abs() < 1e-9);
            assert!((o[1] - (p[1] + 4.0)).abs() < 1e-9);
            assert!((o[2] - (p[2] - 100.0)).abs() < 1e-9);
        }
        // Camera frame output: y flipped, z = depth.
        let cam = frustum_crop(
            &cloud,
            &pose,
            &k,
            &CropParams {
                frame: CropFrame::Camera,
                ..params
            },
        )
        .unwrap();
        assert_eq!(cam.len(), out.len());
        for (c, o) in cam.positions.iter().zip(&out.positions) {
            assert!((c[0] - o[0]).abs() < 1e-9);
            assert!((c[1] + o[1]).abs() < 1e-9);
            assert!((c[2] + o[2]).abs() < 1e-9);
        }
    }

    #[test]
    fn crop_range_and_behind() {
        let cloud = PointCloud::from_positions(vec![
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 200.0],   // behind (above) the camera
            [0.0, 0.0, -5000.0], // too far
            [f64::NAN, 0.0, 0.0],
        ]);
        let k = Intrinsics::from_fov(100, 100, 90.0).unwrap();
        let out = frustum_crop(&cloud, &nadir_pose(), &k, &CropParams::default()).unwrap();
        assert_eq!(out.len(), 1);
        let bad = CropParams {
            fov_deg: Some([0.0, 10.0]),
            ..CropParams::default()
        };
        assert!(frustum_crop(&cloud, &nadir_pose(), &k, &bad).is_err());
    }

    fn random_cloud(n: usize, seed: u64) -> PointCloud {
        let mut rng = SplitMix64::new(seed);
        let mut u = || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        // Clustered: half the points in a small blob.
        let pts = (0..n)
            .map(|i| {
                let s = if i % 2 == 0 { 0.05 } else { 1.0 };
                [u() * s, u() * s, u() * s]
            })
            .collect();
        PointCloud::from_positions(pts)
    }

    fn min_pairwise(p: &[[f64; 3]]) -> f64 {
        let mut m = f64::INFINITY;
        for i in 0..p.len() {
            for j in i + 1..p.len() {
                let d: f64 = (0..3).map(|k| (p[i][k] - p[j][k]).powi(2)).sum();
                m = m.min(d.sqrt());
            }
        }
        m
    }

    #[test]
    fn fps_spreads_points() {
        let cloud = random_cloud(3000, 7);
        let params = SampleParams {
            n: 64,
            ..SampleParams::default()
        };
        let fps = sample(&cloud, &params).unwrap();
        assert_eq!(fps.len(), 64);
        let strat = sample(
            &cloud,
            &SampleParams {
                method: SampleMethod::Stratified,
                ..params
            },
        )
        .unwrap();
        assert_eq!(strat.len(), 64);
        // A random subset of the same size.
        let mut rng = SplitMix64::new(99);
        let mut idx: Vec<usize> = (0..cloud.len()).collect();
        rng.shuffle(&mut idx);
        let rand: Vec<[f64; 3]> = idx[..64].iter().map(|&i| cloud.positions[i]).collect();
        let (f, s, r) = (
            min_pairwise(&fps.positions),
            min_pairwise(&strat.positions),
            min_pairwise(&rand),
        );
        assert!(f > 3.0 * r, "fps {f} random {r}");
        assert!(s > r, "stratified {s} random {r}");
        // No duplicates.
        assert!(f > 0.0 && s > 0.0);
    }

    #[test]
    fn sampling_is_deterministic_and_seeded() {
        let cloud = random_cloud(2000, 3);
        for method in [SampleMethod::FarthestPoint, SampleMethod::Stratified] {
            let p = SampleParams {
                n: 100,
                method,
                seed: 5,
                fps_max_input: 500,
            };
            let a = sample(&cloud, &p).unwrap();
            let b = sample(&cloud, &p).unwrap();
            assert_eq!(a, b);
            let c = sample(&cloud, &SampleParams { seed: 6, ..p }).unwrap();
            assert_ne!(a, c);
        }
    }

    #[test]
    fn replacement_only_when_too_few() {
        let mut cloud = random_cloud(10, 1);
        cloud.intensity = Some((0..10).map(|i| i as f32).collect());
        let out = sample(
            &cloud,
            &SampleParams {
                n: 25,
                ..SampleParams::default()
            },
        )
        .unwrap();
        let ids: Vec<usize> = out.intensity.unwrap().iter().map(|&v| v as usize).collect();
        assert_eq!(&ids[..10], &(0..10).collect::<Vec<_>>()[..]);
        // Each point appears 2 or 3 times (a cycled permutation).
        for i in 0..10 {
            let c = ids.iter().filter(|&&j| j == i).count();
            assert!(c == 2 || c == 3, "point {i} appears {c} times");
        }
        assert!(sample(&PointCloud::default(), &SampleParams::default()).is_err());
    }

    #[test]
    fn normalisation_max_norm_one() {
        let mut cloud = random_cloud(500, 11);
        let orig = cloud.positions.clone();
        let (c, s) = normalize_unit_sphere(&mut cloud);
        let max = cloud
            .positions
            .iter()
            .map(|p| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt())
            .fold(0.0, f64::max);
        assert!((max - 1.0).abs() < 1e-12);
        let mean: Vec<f64> = (0..3)
            .map(|k| cloud.positions.iter().map(|p| p[k]).sum::<f64>() / 500.0)
            .collect();
        assert!(mean.iter().all(|m| m.abs() < 1e-12));
        for (p, o) in cloud.positions.iter().zip(&orig) {
            for k in 0..3 {
                assert!((p[k] * s + c[k] - o[k]).abs() < 1e-12);
            }
        }
    }
}

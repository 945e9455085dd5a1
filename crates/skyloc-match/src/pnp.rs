//! Camera pose from 2D-3D correspondences: Grunert's P3P (the quartic
//! built by polynomial elimination, solved for all its real roots) inside
//! a locally optimised MSAC, then Levenberg-Marquardt on the reprojection
//! error with a Huber kernel, and the covariance of the result. For flat
//! ground a second minimal solver ([`MinimalSolver::Homography`]) draws
//! four points, fits the plane-to-image homography (DLT) on the ground
//! plane fitted to all world points and decomposes it with the known
//! intrinsics: one hypothesis per sample instead of up to four.
//!
//! Observations are **undistorted normalised** image coordinates
//! (`x / z`, `y / z` in the camera frame); errors are measured in pixels
//! through the focal lengths. Poses are world to camera (`x_cam = R x + t`).

use crate::{Error, Result};
use skyloc_core::pose::{Mat3, Pose, Quat};
use skyloc_core::rng::SplitMix64;

/// Points closer than this (relative to the sample's extent) count as
/// coincident or collinear for a minimal sample.
const DEGENERATE_REL: f64 = 1e-6;
/// Durand-Kerner iterations for the P3P quartic.
const QUARTIC_ITERATIONS: usize = 200;
/// A root is real when its imaginary part is below this.
const REAL_ROOT_TOL: f64 = 1e-6;
/// Levenberg-Marquardt: first damping, and its growth / shrink factors.
const LM_LAMBDA0: f64 = 1e-4;
const LM_GROW: f64 = 10.0;
const LM_SHRINK: f64 = 0.3;
/// Relative cost change that ends Levenberg-Marquardt.
const LM_TOLERANCE: f64 = 1e-10;
/// Samples drawn before a degenerate draw is given up on.
const MAX_DRAWS_PER_ITERATION: usize = 20;
/// [`MinimalSolver::Auto`] takes the homography when the world points'
/// RMS distance from their fitted plane is below this fraction of their
/// extent.
pub const PLANAR_REL: f64 = 0.01;
/// Smallest pivot of the dense solvers.
const MIN_PIVOT: f64 = 1e-300;

type V3 = [f64; 3];

fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
fn scale(a: V3, s: f64) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
fn dot(a: V3, b: V3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: V3, b: V3) -> V3 {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn norm(a: V3) -> f64 {
    dot(a, a).sqrt()
}
fn unit(a: V3) -> Option<V3> {
    let n = norm(a);
    (n > 0.0 && n.is_finite()).then(|| scale(a, 1.0 / n))
}
fn mat_vec(m: &Mat3, v: V3) -> V3 {
    [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
}
fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut out = [[0.0; 3]; 3];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    out
}
fn transpose(m: &Mat3) -> Mat3 {
    [
        [m[0][0], m[1][0], m[2][0]],
        [m[0][1], m[1][1], m[2][1]],
        [m[0][2], m[1][2], m[2][2]],
    ]
}
/// Columns `a, b, c` as a matrix.
fn from_columns(a: V3, b: V3, c: V3) -> Mat3 {
    [[a[0], b[0], c[0]], [a[1], b[1], c[1]], [a[2], b[2], c[2]]]
}

/// Rodrigues: the rotation matrix of rotation vector `w`.
fn exp_so3(w: V3) -> Mat3 {
    let th = norm(w);
    let k = [[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]];
    let (a, b) = if th < 1e-8 {
        (1.0, 0.5)
    } else {
        (th.sin() / th, (1.0 - th.cos()) / (th * th))
    };
    let k2 = mat_mul(&k, &k);
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = f64::from(u8::from(i == j)) + a * k[i][j] + b * k2[i][j];
        }
    }
    r
}

/// A camera hypothesis: world-to-camera rotation `r` and camera centre `c`
/// (`x_cam = r (x - c)`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    /// World-to-camera rotation matrix.
    pub r: Mat3,
    /// Camera centre in world coordinates.
    pub c: V3,
}

impl CameraPose {
    /// A world point in camera coordinates.
    pub fn to_camera(&self, x: V3) -> V3 {
        mat_vec(&self.r, sub(x, self.c))
    }

    /// As a skyloc pose (world to camera, `t = -R c`).
    pub fn to_pose(&self) -> Result<Pose> {
        let q = Quat::from_matrix_nearest(&self.r)?;
        let t = scale(mat_vec(&self.r, self.c), -1.0);
        Ok(Pose::new(q, t))
    }
}

/// Polynomial coefficients, lowest degree first.
fn poly_mul(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            out[i + j] += x * y;
        }
    }
    out
}
fn poly_add(a: &[f64], b: &[f64], sb: f64) -> Vec<f64> {
    let n = a.len().max(b.len());
    (0..n)
        .map(|i| a.get(i).copied().unwrap_or(0.0) + sb * b.get(i).copied().unwrap_or(0.0))
        .collect()
}

/// Real roots of a polynomial of degree <= 4 (lowest degree first), by
/// Durand-Kerner on the monic form, polished by Newton.
fn real_roots(p: &[f64]) -> Vec<f64> {
    let mut deg = p.len() - 1;
    while deg > 0 && p[deg].abs() <= 1e-14 * p.iter().map(|v| v.abs()).fold(0.0, f64::max) {
        deg -= 1;
    }
    if deg == 0 {
        return Vec::new();
    }
    let lead = p[deg];
    let c: Vec<f64> = p[..=deg].iter().map(|v| v / lead).collect();
    let eval = |z: (f64, f64)| -> (f64, f64) {
        let mut acc = (1.0, 0.0);
        for k in (0..deg).rev() {
            acc = (acc.0 * z.0 - acc.1 * z.1 + c[k], acc.0 * z.1 + acc.1 * z.0);
        }
        acc
    };
    // Start on a circle of the Cauchy bound's radius, off the real axis.
    let bound = 1.0 + c[..deg].iter().map(|v| v.abs()).fold(0.0, f64::max);
    let mut z: Vec<(f64, f64)> = (0..deg)
        .map(|k| {
            let a = 0.4 + std::f64::consts::TAU * k as f64 / deg as f64;
            (bound * a.cos(), bound * a.sin())
        })
        .collect();
    for _ in 0..QUARTIC_ITERATIONS {
        let mut moved = 0.0f64;
        for i in 0..deg {
            let num = eval(z[i]);
            let mut den = (1.0, 0.0);
            for (j, zj) in z.iter().enumerate() {
                if j != i {
                    let d = (z[i].0 - zj.0, z[i].1 - zj.1);
                    den = (den.0 * d.0 - den.1 * d.1, den.0 * d.1 + den.1 * d.0);
                }
            }
            let dd = den.0 * den.0 + den.1 * den.1;
            if dd == 0.0 {
                continue;
            }
            let q = (
                (num.0 * den.0 + num.1 * den.1) / dd,
                (num.1 * den.0 - num.0 * den.1) / dd,
            );
            z[i] = (z[i].0 - q.0, z[i].1 - q.1);
            moved = moved.max(q.0.abs() + q.1.abs());
        }
        if moved < 1e-15 * bound {
            break;
        }
    }
    let deriv: Vec<f64> = (1..=deg).map(|k| k as f64 * c[k]).collect();
    let horner = |coef: &[f64], x: f64| coef.iter().rev().fold(0.0, |acc, v| acc * x + v);
    z.into_iter()
        .filter(|r| r.1.abs() <= REAL_ROOT_TOL * (1.0 + r.0.abs()))
        .map(|r| {
            let mut x = r.0;
            for _ in 0..3 {
                let d = horner(&deriv, x);
                if d != 0.0 {
                    x -= horner(&c, x) / d;
                }
            }
            x
        })
        .collect()
}

/// Grunert's P3P: the camera poses that see world points `x[i]` along unit
/// bearings `f[i]` (camera frame). Up to four solutions.
pub fn p3p(f: [V3; 3], x: [V3; 3]) -> Vec<CameraPose> {
    let a2 = dot(sub(x[1], x[2]), sub(x[1], x[2]));
    let b2 = dot(sub(x[0], x[2]), sub(x[0], x[2]));
    let c2 = dot(sub(x[0], x[1]), sub(x[0], x[1]));
    if a2 <= 0.0 || b2 <= 0.0 || c2 <= 0.0 {
        return Vec::new();
    }
    let (ca, cb, cg) = (dot(f[1], f[2]), dot(f[0], f[2]), dot(f[0], f[1]));
    // s2 = u s1, s3 = v s1. With B(v) = 1 + v^2 - 2 v cos(beta):
    //   E1: b2 (u^2 + v^2 - 2 u v cos(alpha)) = a2 B(v)
    //   E2: b2 (1 + u^2 - 2 u cos(gamma))     = c2 B(v)
    // E1 - E2 is linear in u: u = N(v) / D(v); E2 * D^2 is a quartic.
    let bv = [1.0, -2.0 * cb, 1.0];
    let n = poly_add(&poly_mul(&[a2 - c2], &bv), &[-b2, 0.0, b2], -1.0);
    let d = [2.0 * b2 * cg, -2.0 * b2 * ca];
    let d2 = poly_mul(&d, &d);
    let quartic = {
        let mut q = poly_add(&d2, &poly_mul(&n, &n), 1.0);
        q = poly_add(&q, &poly_mul(&poly_mul(&n, &d), &[2.0 * cg]), -1.0);
        q = poly_mul(&q, &[b2]);
        poly_add(&q, &poly_mul(&poly_mul(&bv, &d2), &[c2]), -1.0)
    };
    let horner = |coef: &[f64], v: f64| coef.iter().rev().fold(0.0, |acc, c| acc * v + c);
    let mut out = Vec::new();
    for v in real_roots(&quartic) {
        let dv = horner(&d, v);
        let bvv = horner(&bv, v);
        if v <= 0.0 || dv.abs() < 1e-12 || bvv <= 0.0 {
            continue;
        }
        let u = horner(&n, v) / dv;
        if u <= 0.0 {
            continue;
        }
        let s1 = (b2 / bvv).sqrt();
        let cam = [scale(f[0], s1), scale(f[1], u * s1), scale(f[2], v * s1)];
        if let Some(pose) = absolute_orientation(&cam, &x) {
            out.push(pose);
        }
    }
    out
}

/// The rigid motion taking three world points onto three camera-frame
/// points, exact for congruent triangles: orthonormal frames built on each
/// triangle, `R = F_cam F_world^T`.
fn absolute_orientation(cam: &[V3; 3], world: &[V3; 3]) -> Option<CameraPose> {
    let frame = |p: &[V3; 3]| -> Option<Mat3> {
        let e1 = unit(sub(p[1], p[0]))?;
        let e3 = unit(cross(e1, sub(p[2], p[0])))?;
        let e2 = cross(e3, e1);
        Some(from_columns(e1, e2, e3))
    };
    let (fc, fw) = (frame(cam)?, frame(world)?);
    let r = mat_mul(&fc, &transpose(&fw));
    // x_cam = R (x - c)  =>  c = x - R^T x_cam, averaged over the points.
    let rt = transpose(&r);
    let c = (0..3)
        .map(|i| sub(world[i], mat_vec(&rt, cam[i])))
        .fold([0.0; 3], add);
    Some(CameraPose {
        r,
        c: scale(c, 1.0 / 3.0),
    })
}

/// The minimal solver inside the RANSAC loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MinimalSolver {
    /// Grunert's P3P on three points: any scene.
    #[default]
    P3p,
    /// Four points on the ground plane fitted to all world points: a DLT
    /// homography decomposed with the known intrinsics (flat ground).
    Homography,
    /// The homography when the world points lie within [`PLANAR_REL`] of
    /// their fitted plane, else P3P.
    Auto,
}

/// A plane `z = a x + b y + c` fitted to world points: its origin (at the
/// points' centroid), an orthonormal basis `(e1, e2, n)` with `n` the
/// upward normal, and the RMS vertical residual.
#[derive(Debug, Clone, Copy, PartialEq)]
struct GroundPlane {
    origin: V3,
    e1: V3,
    e2: V3,
    n: V3,
    rms: f64,
}

impl GroundPlane {
    /// Least-squares fit; `None` for fewer than three points or points on
    /// a vertical line or plane.
    fn fit(points: &[V3]) -> Option<Self> {
        if points.len() < 3 {
            return None;
        }
        let inv = 1.0 / points.len() as f64;
        let mean = points
            .iter()
            .fold([0.0; 3], |m, p| add(m, *p))
            .map(|v| v * inv);
        let (mut sxx, mut sxy, mut syy, mut sxz, mut syz) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for p in points {
            let d = sub(*p, mean);
            sxx += d[0] * d[0];
            sxy += d[0] * d[1];
            syy += d[1] * d[1];
            sxz += d[0] * d[2];
            syz += d[1] * d[2];
        }
        let [a, b] = solve_n([[sxx, sxy], [sxy, syy]], [sxz, syz])?;
        let rms = (points
            .iter()
            .map(|p| {
                let d = sub(*p, mean);
                let r = d[2] - a * d[0] - b * d[1];
                r * r
            })
            .sum::<f64>()
            * inv)
            .sqrt();
        let e1 = unit([1.0, 0.0, a])?;
        let n = unit([-a, -b, 1.0])?;
        let e2 = cross(n, e1);
        Some(Self {
            origin: mean,
            e1,
            e2,
            n,
            rms,
        })
    }

    /// Plane coordinates of `x` (divided by `span`).
    fn coords(&self, x: V3, span: f64) -> [f64; 2] {
        let d = sub(x, self.origin);
        [dot(d, self.e1) / span, dot(d, self.e2) / span]
    }
}

/// Camera from four plane points (`uv`, plane coordinates divided by
/// `span`) and their normalised image points: the DLT homography with
/// `h33 = 1`, decomposed as `H = λ [s R e1, s R e2, R (o - C)]` (`s` =
/// `span`), the
/// rotation projected onto SO(3). `None` when the system is singular or
/// the plane would lie behind the camera.
fn homography_pose(
    uv: [[f64; 2]; 4],
    img: [[f64; 2]; 4],
    plane: &GroundPlane,
    span: f64,
) -> Option<CameraPose> {
    let mut a = [[0.0; 8]; 8];
    let mut b = [0.0; 8];
    for (k, ([u, v], [x, y])) in uv.iter().zip(img).enumerate() {
        a[2 * k] = [*u, *v, 1.0, 0.0, 0.0, 0.0, -x * u, -x * v];
        b[2 * k] = x;
        a[2 * k + 1] = [0.0, 0.0, 0.0, *u, *v, 1.0, -y * u, -y * v];
        b[2 * k + 1] = y;
    }
    let h = solve_n(a, b)?;
    let c1 = [h[0], h[3], h[6]];
    let c2 = [h[1], h[4], h[7]];
    let c3 = [h[2], h[5], 1.0];
    // The plane's origin is in front of the camera: R (o - C) has z > 0.
    let k = 0.5 * (norm(c1) + norm(c2));
    if !(k.is_finite() && k > 0.0) {
        return None;
    }
    let k = if c3[2] < 0.0 { -k } else { k };
    let ra = scale(c1, 1.0 / k);
    let rb = scale(c2, 1.0 / k);
    let rn = cross(ra, rb);
    // M = [R e1, R e2, R n] (columns) = R E, so R = M E^T.
    let m = from_columns(ra, rb, rn);
    let e = from_columns(plane.e1, plane.e2, plane.n);
    let r_lin = mat_mul(&m, &transpose(&e));
    let r = Quat::from_matrix_nearest(&r_lin).ok()?.to_rotation_matrix();
    let lambda = k / span;
    let oc = mat_vec(&transpose(&r), scale(c3, 1.0 / lambda));
    Some(CameraPose {
        r,
        c: sub(plane.origin, oc),
    })
}

/// Settings of [`solve`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RansacParams {
    /// Inlier threshold on the reprojection error (pixels).
    pub threshold_px: f64,
    /// Most hypotheses drawn.
    pub max_iterations: usize,
    /// Stop once a hypothesis this likely to be all-inlier was drawn.
    pub confidence: f64,
    /// Seed of the sampler.
    pub seed: u64,
    /// Huber kernel width of the final refinement, pixels.
    pub huber_px: f64,
    /// Levenberg-Marquardt iterations of each refinement.
    pub refine_iterations: usize,
    /// The minimal solver.
    #[serde(default)]
    pub solver: MinimalSolver,
}

impl Default for RansacParams {
    fn default() -> Self {
        Self {
            threshold_px: 4.0,
            max_iterations: 10_000,
            confidence: 0.9999,
            seed: 0,
            huber_px: 2.0,
            refine_iterations: 30,
            solver: MinimalSolver::P3p,
        }
    }
}

/// The 2D-3D problem: observations (undistorted normalised coordinates),
/// their world points, and the focal lengths that turn normalised errors
/// into pixels.
#[derive(Debug, Clone, Copy)]
pub struct Correspondences<'a> {
    /// Normalised image coordinates.
    pub observations: &'a [[f64; 2]],
    /// World points, one per observation.
    pub points: &'a [[f64; 3]],
    /// `(fx, fy)` in pixels.
    pub focal: [f64; 2],
}

/// A pose with its support.
#[derive(Debug, Clone, PartialEq)]
pub struct PnpResult {
    /// The refined camera.
    pub camera: CameraPose,
    /// Inlier flags (reprojection error below the threshold, in front).
    pub inliers: Vec<bool>,
    /// Number of inliers.
    pub inlier_count: usize,
    /// RMS reprojection error of the inliers (pixels).
    pub rmse_px: f64,
    /// Covariance of (rotation vector (rad), centre) from the refinement:
    /// row-major 6 x 6, the Huber-weighted Gauss-Newton inverse scaled by
    /// the residual variance.
    pub covariance: [[f64; 6]; 6],
    /// Hypotheses drawn.
    pub iterations: usize,
}

impl PnpResult {
    /// One-sigma position uncertainty (root of the trace of the centre's
    /// covariance), world units.
    pub fn position_sigma(&self) -> f64 {
        (3..6)
            .map(|i| self.covariance[i][i])
            .sum::<f64>()
            .max(0.0)
            .sqrt()
    }

    /// One-sigma rotation uncertainty (degrees).
    pub fn rotation_sigma_deg(&self) -> f64 {
        (0..3)
            .map(|i| self.covariance[i][i])
            .sum::<f64>()
            .max(0.0)
            .sqrt()
            .to_degrees()
    }
}

/// Squared pixel error of one correspondence, or `None` behind the camera.
fn error2(cam: &CameraPose, obs: [f64; 2], x: V3, focal: [f64; 2]) -> Option<f64> {
    let p = cam.to_camera(x);
    if p[2] <= 0.0 {
        return None;
    }
    let ex = focal[0] * (p[0] / p[2] - obs[0]);
    let ey = focal[1] * (p[1] / p[2] - obs[1]);
    Some(ex * ex + ey * ey)
}

/// MSAC score (lower is better) and inlier count.
fn score(cam: &CameraPose, c: &Correspondences, th2: f64) -> (f64, usize) {
    let mut cost = 0.0;
    let mut n = 0;
    for (o, x) in c.observations.iter().zip(c.points) {
        match error2(cam, *o, *x, c.focal) {
            Some(e) if e < th2 => {
                cost += e;
                n += 1;
            }
            _ => cost += th2,
        }
    }
    (cost, n)
}

fn inlier_flags(cam: &CameraPose, c: &Correspondences, th2: f64) -> Vec<bool> {
    c.observations
        .iter()
        .zip(c.points)
        .map(|(o, x)| error2(cam, *o, *x, c.focal).is_some_and(|e| e < th2))
        .collect()
}

/// Solve `a x = b` (N x N) by Gaussian elimination with partial pivoting.
fn solve_n<const N: usize>(mut a: [[f64; N]; N], mut b: [f64; N]) -> Option<[f64; N]> {
    for col in 0..N {
        let piv = (col..N).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[piv][col].abs() < MIN_PIVOT {
            return None;
        }
        a.swap(col, piv);
        b.swap(col, piv);
        let (pivot, pb) = (a[col], b[col]);
        for row in col + 1..N {
            let f = a[row][col] / pivot[col];
            for (x, p) in a[row][col..].iter_mut().zip(&pivot[col..]) {
                *x -= f * p;
            }
            b[row] -= f * pb;
        }
    }
    let mut x = [0.0; N];
    for row in (0..N).rev() {
        let s: f64 = (row + 1..N).map(|k| a[row][k] * x[k]).sum();
        x[row] = (b[row] - s) / a[row][row];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

fn solve6(a: [[f64; 6]; 6], b: [f64; 6]) -> Option<[f64; 6]> {
    solve_n(a, b)
}

/// Normal equations of the Huber-weighted reprojection error at `cam`
/// over the selected correspondences: (H, g, cost, count).
fn normal_equations(
    cam: &CameraPose,
    c: &Correspondences,
    select: &[bool],
    huber: f64,
) -> ([[f64; 6]; 6], [f64; 6], f64, usize) {
    let mut h = [[0.0; 6]; 6];
    let mut g = [0.0; 6];
    let mut cost = 0.0;
    let mut n = 0;
    for ((o, x), &s) in c.observations.iter().zip(c.points).zip(select) {
        if !s {
            continue;
        }
        let p = cam.to_camera(*x);
        if p[2] <= 0.0 {
            continue;
        }
        let (fx, fy) = (c.focal[0], c.focal[1]);
        let iz = 1.0 / p[2];
        let r = [fx * (p[0] * iz - o[0]), fy * (p[1] * iz - o[1])];
        let e = (r[0] * r[0] + r[1] * r[1]).sqrt();
        let w = if e <= huber { 1.0 } else { huber / e };
        cost += if e <= huber {
            0.5 * e * e
        } else {
            huber * (e - 0.5 * huber)
        };
        n += 1;
        // d r / d p.
        let drdp = [
            [fx * iz, 0.0, -fx * p[0] * iz * iz],
            [0.0, fy * iz, -fy * p[1] * iz * iz],
        ];
        // d p / d w = -[p]x (left perturbation); d p / d c = -R.
        let dpdw = [[0.0, p[2], -p[1]], [-p[2], 0.0, p[0]], [p[1], -p[0], 0.0]];
        let mut j = [[0.0; 6]; 2];
        for row in 0..2 {
            for k in 0..3 {
                j[row][k] = (0..3).map(|m| drdp[row][m] * dpdw[m][k]).sum();
                j[row][3 + k] = -(0..3).map(|m| drdp[row][m] * cam.r[m][k]).sum::<f64>();
            }
        }
        for a in 0..6 {
            g[a] += w * (j[0][a] * r[0] + j[1][a] * r[1]);
            for b in 0..6 {
                h[a][b] += w * (j[0][a] * j[0][b] + j[1][a] * j[1][b]);
            }
        }
    }
    (h, g, cost, n)
}

/// Levenberg-Marquardt on the Huber reprojection error of the selected
/// correspondences; returns the refined camera and the final (H, cost, n).
fn refine(
    mut cam: CameraPose,
    c: &Correspondences,
    select: &[bool],
    huber: f64,
    iterations: usize,
) -> (CameraPose, [[f64; 6]; 6], f64, usize) {
    let mut lambda = LM_LAMBDA0;
    let (mut h, mut g, mut cost, mut n) = normal_equations(&cam, c, select, huber);
    for _ in 0..iterations {
        if n < 3 {
            break;
        }
        let mut damped = h;
        for (i, row) in damped.iter_mut().enumerate() {
            row[i] += lambda * h[i][i].max(1e-12);
        }
        let Some(delta) = solve6(damped, g.map(|v| -v)) else {
            break;
        };
        let trial = CameraPose {
            r: mat_mul(&exp_so3([delta[0], delta[1], delta[2]]), &cam.r),
            c: add(cam.c, [delta[3], delta[4], delta[5]]),
        };
        let (h2, g2, cost2, n2) = normal_equations(&trial, c, select, huber);
        if n2 == n && cost2 <= cost {
            let done = (cost - cost2) <= LM_TOLERANCE * cost.max(f64::MIN_POSITIVE);
            (cam, h, g, cost, n) = (trial, h2, g2, cost2, n2);
            lambda *= LM_SHRINK;
            if done {
                break;
            }
        } else {
            lambda *= LM_GROW;
        }
    }
    (cam, h, cost, n)
}

fn covariance(h: &[[f64; 6]; 6], sigma2: f64) -> [[f64; 6]; 6] {
    let mut out = [[f64::INFINITY; 6]; 6];
    for k in 0..6 {
        let mut e = [0.0; 6];
        e[k] = 1.0;
        match solve6(*h, e) {
            Some(col) => {
                for i in 0..6 {
                    out[i][k] = col[i] * sigma2;
                }
            }
            None => return out,
        }
    }
    out
}

/// Robust pose from correspondences: P3P hypotheses scored by MSAC, each
/// new best locally optimised (refined on its inliers and rescored), then
/// a final Huber refinement. `accept(camera)` can veto hypotheses (a
/// prior's search radius, a plausible height). `None` when no hypothesis
/// has at least four inliers.
pub fn solve(
    c: &Correspondences,
    params: &RansacParams,
    accept: &dyn Fn(&CameraPose) -> bool,
) -> Result<Option<PnpResult>> {
    let n = c.observations.len();
    if n != c.points.len() {
        return Err(Error::input(format!(
            "{} observations but {} points",
            n,
            c.points.len()
        )));
    }
    if !(params.threshold_px > 0.0
        && params.huber_px > 0.0
        && params.confidence > 0.0
        && params.confidence < 1.0)
    {
        return Err(Error::input(format!(
            "RANSAC parameters out of range: threshold {} px, huber {} px, confidence {}",
            params.threshold_px, params.huber_px, params.confidence
        )));
    }
    if n < 4 {
        return Ok(None);
    }
    let bearings: Vec<V3> = c
        .observations
        .iter()
        .map(|o| unit([o[0], o[1], 1.0]).unwrap_or([0.0, 0.0, 1.0]))
        .collect();
    let extent = {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in c.points {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        norm(sub(hi, lo)).max(f64::MIN_POSITIVE)
    };
    let th2 = params.threshold_px * params.threshold_px;
    let plane = match params.solver {
        MinimalSolver::P3p => None,
        MinimalSolver::Homography => {
            Some(GroundPlane::fit(c.points).ok_or_else(|| {
                Error::input("homography solver: no ground plane fits the points")
            })?)
        }
        MinimalSolver::Auto => GroundPlane::fit(c.points).filter(|p| p.rms < PLANAR_REL * extent),
    };
    let uv: Vec<[f64; 2]> = plane
        .as_ref()
        .map(|p| c.points.iter().map(|x| p.coords(*x, extent)).collect())
        .unwrap_or_default();
    let sample_size = if plane.is_some() { 4 } else { 3 };
    let mut rng = SplitMix64::new(params.seed);
    let mut best: Option<(f64, usize, CameraPose)> = None;
    let mut needed = params.max_iterations;
    let mut it = 0;
    while it < needed.min(params.max_iterations) {
        it += 1;
        let hypotheses = match &plane {
            Some(p) => {
                let Some(idx) = draw_planar(&mut rng, &uv) else {
                    continue;
                };
                homography_pose(
                    idx.map(|i| uv[i]),
                    idx.map(|i| c.observations[i]),
                    p,
                    extent,
                )
                .into_iter()
                .collect::<Vec<_>>()
            }
            None => {
                let Some(idx) = draw(&mut rng, n, c.points, extent) else {
                    continue;
                };
                p3p(idx.map(|i| bearings[i]), idx.map(|i| c.points[i]))
            }
        };
        for cam in hypotheses {
            if !accept(&cam) {
                continue;
            }
            let (cost, count) = score(&cam, c, th2);
            if best.as_ref().is_some_and(|b| cost >= b.0) {
                continue;
            }
            // Local optimisation: refine on this hypothesis's inliers.
            let mut cand = (cost, count, cam);
            if count >= 4 {
                let flags = inlier_flags(&cam, c, th2);
                let (lo, _, _, _) = refine(
                    cam,
                    c,
                    &flags,
                    params.threshold_px,
                    params.refine_iterations,
                );
                let (lcost, lcount) = score(&lo, c, th2);
                if lcost < cost && accept(&lo) {
                    cand = (lcost, lcount, lo);
                }
            }
            let w = cand.1 as f64 / n as f64;
            best = Some(cand);
            needed = iterations_needed(w, sample_size, params.confidence, params.max_iterations);
        }
    }
    let Some((_, count, cam)) = best else {
        return Ok(None);
    };
    if count < 4 {
        return Ok(None);
    }
    // Final refinement with the Huber kernel, twice re-selecting inliers.
    let mut cam = cam;
    let mut flags = inlier_flags(&cam, c, th2);
    let mut last = (refine(cam, c, &flags, params.huber_px, 0).1, 0.0, 0usize);
    for _ in 0..2 {
        let (refined, h, cost, used) =
            refine(cam, c, &flags, params.huber_px, params.refine_iterations);
        cam = refined;
        last = (h, cost, used);
        flags = inlier_flags(&cam, c, th2);
    }
    let inlier_count = flags.iter().filter(|&&f| f).count();
    if inlier_count < 4 {
        return Ok(None);
    }
    let sq: f64 = c
        .observations
        .iter()
        .zip(c.points)
        .zip(&flags)
        .filter(|(_, f)| **f)
        .filter_map(|((o, x), _)| error2(&cam, *o, *x, c.focal))
        .sum();
    let rmse_px = (sq / inlier_count as f64).sqrt();
    let (h, _, used) = last;
    let dof = (2 * used).saturating_sub(6).max(1) as f64;
    let sigma2 = sq / dof;
    Ok(Some(PnpResult {
        camera: cam,
        inliers: flags,
        inlier_count,
        rmse_px,
        covariance: covariance(&h, sigma2),
        iterations: it,
    }))
}

fn iterations_needed(inlier_ratio: f64, sample_size: i32, confidence: f64, max: usize) -> usize {
    let p_good = inlier_ratio.powi(sample_size);
    if p_good >= 1.0 {
        return 1;
    }
    if p_good <= 0.0 {
        return max;
    }
    let k = (1.0 - confidence).ln() / (1.0 - p_good).ln();
    if k.is_finite() {
        (k.ceil() as usize).clamp(1, max)
    } else {
        max
    }
}

/// Three distinct indices whose world points span a triangle.
fn draw(rng: &mut SplitMix64, n: usize, points: &[[f64; 3]], extent: f64) -> Option<[usize; 3]> {
    for _ in 0..MAX_DRAWS_PER_ITERATION {
        let a = rng.below(n);
        let b = rng.below(n);
        let c = rng.below(n);
        if a == b || b == c || a == c {
            continue;
        }
        let area = norm(cross(sub(points[b], points[a]), sub(points[c], points[a])));
        if area > DEGENERATE_REL * extent * extent {
            return Some([a, b, c]);
        }
    }
    None
}

/// Four distinct indices of plane points no three of which are collinear.
fn draw_planar(rng: &mut SplitMix64, uv: &[[f64; 2]]) -> Option<[usize; 4]> {
    let n = uv.len();
    let area = |a: [f64; 2], b: [f64; 2], c: [f64; 2]| {
        ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])).abs()
    };
    for _ in 0..MAX_DRAWS_PER_ITERATION {
        let idx = [rng.below(n), rng.below(n), rng.below(n), rng.below(n)];
        let distinct = (0..4).all(|i| (i + 1..4).all(|j| idx[i] != idx[j]));
        if !distinct {
            continue;
        }
        let p = idx.map(|i| uv[i]);
        let ok = [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]
            .iter()
            .all(|t| area(p[t[0]], p[t[1]], p[t[2]]) > DEGENERATE_REL);
        if ok {
            return Some(idx);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn random_camera(rng: &mut SplitMix64) -> CameraPose {
        let w = [rng.normal() * 0.3, rng.normal() * 0.3, rng.uniform() * 6.0];
        // Looking down: camera z towards world -z, rotated about the vertical.
        let down = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];
        CameraPose {
            r: mat_mul(&down, &exp_so3(w)),
            c: [
                rng.normal() * 50.0,
                rng.normal() * 50.0,
                80.0 + rng.uniform() * 100.0,
            ],
        }
    }

    fn scene(rng: &mut SplitMix64, cam: &CameraPose, n: usize) -> (Vec<[f64; 2]>, Vec<V3>) {
        let mut obs = Vec::new();
        let mut pts = Vec::new();
        while obs.len() < n {
            let x = [
                cam.c[0] + rng.normal() * 60.0,
                cam.c[1] + rng.normal() * 60.0,
                rng.uniform() * 20.0,
            ];
            let p = cam.to_camera(x);
            if p[2] > 1.0 && (p[0] / p[2]).abs() < 0.8 && (p[1] / p[2]).abs() < 0.6 {
                obs.push([p[0] / p[2], p[1] / p[2]]);
                pts.push(x);
            }
        }
        (obs, pts)
    }

    /// 60 % of `obs` replaced by random observations, 1 px noise on the rest.
    fn with_outliers(rng: &mut SplitMix64, obs: &mut [[f64; 2]], focal: [f64; 2]) {
        for (i, o) in obs.iter_mut().enumerate() {
            if i % 5 < 3 {
                *o = [rng.uniform() * 1.6 - 0.8, rng.uniform() * 1.2 - 0.6];
            } else {
                o[0] += rng.normal() / focal[0];
                o[1] += rng.normal() / focal[1];
            }
        }
    }

    fn rot_err_deg(a: &Mat3, b: &Mat3) -> f64 {
        let m = mat_mul(a, &transpose(b));
        let tr = m[0][0] + m[1][1] + m[2][2];
        ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
    }

    /// Points on a tilted plane `z = 0.05 x - 0.02 y + 12` seen by `cam`.
    fn flat_scene(rng: &mut SplitMix64, cam: &CameraPose, n: usize) -> (Vec<[f64; 2]>, Vec<V3>) {
        let mut obs = Vec::new();
        let mut pts = Vec::new();
        while obs.len() < n {
            let (x, y) = (
                cam.c[0] + rng.normal() * 60.0,
                cam.c[1] + rng.normal() * 60.0,
            );
            let p3 = [x, y, 0.05 * x - 0.02 * y + 12.0];
            let p = cam.to_camera(p3);
            if p[2] > 1.0 && (p[0] / p[2]).abs() < 0.8 && (p[1] / p[2]).abs() < 0.6 {
                obs.push([p[0] / p[2], p[1] / p[2]]);
                pts.push(p3);
            }
        }
        (obs, pts)
    }

    #[test]
    fn homography_recovers_cameras_over_flat_ground_exactly() {
        let mut rng = SplitMix64::new(21);
        for _ in 0..100 {
            let cam = random_camera(&mut rng);
            let (obs, pts) = flat_scene(&mut rng, &cam, 40);
            let plane = GroundPlane::fit(&pts).unwrap();
            assert!(plane.rms < 1e-9, "{}", plane.rms);
            assert!(
                (dot(plane.n, [0.0, 0.0, 1.0]) - 1.0 / (1.0f64 + 0.0025 + 0.0004).sqrt()).abs()
                    < 1e-12
            );
            let span = 100.0;
            let uv: Vec<[f64; 2]> = pts.iter().map(|x| plane.coords(*x, span)).collect();
            let idx = draw_planar(&mut rng, &uv).unwrap();
            let got =
                homography_pose(idx.map(|i| uv[i]), idx.map(|i| obs[i]), &plane, span).unwrap();
            assert!(
                rot_err_deg(&got.r, &cam.r) < 1e-4,
                "{}",
                rot_err_deg(&got.r, &cam.r)
            );
            assert!(norm(sub(got.c, cam.c)) < 1e-4, "{:?} vs {:?}", got.c, cam.c);
        }
        // Points on a vertical line fit no plane.
        assert!(GroundPlane::fit(&[[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 2.0]]).is_none());
    }

    #[test]
    fn homography_ransac_over_flat_ground_equals_p3p_and_auto_chooses_by_flatness() {
        let mut rng = SplitMix64::new(8);
        let cam = random_camera(&mut rng);
        let (mut obs, pts) = flat_scene(&mut rng, &cam, 300);
        let focal = [800.0, 800.0];
        with_outliers(&mut rng, &mut obs, focal);
        let c = Correspondences {
            observations: &obs,
            points: &pts,
            focal,
        };
        let run = |solver| {
            let p = RansacParams {
                solver,
                ..RansacParams::default()
            };
            solve(&c, &p, &|_| true).unwrap().unwrap()
        };
        let (h, p3, auto) = (
            run(MinimalSolver::Homography),
            run(MinimalSolver::P3p),
            run(MinimalSolver::Auto),
        );
        for r in [&h, &p3] {
            assert!((115..=125).contains(&r.inlier_count), "{}", r.inlier_count);
            assert!(norm(sub(r.camera.c, cam.c)) < 0.5);
            assert!(rot_err_deg(&r.camera.r, &cam.r) < 0.1);
        }
        // Same inliers, same refined optimum.
        assert_eq!(h.inliers, p3.inliers);
        assert!(norm(sub(h.camera.c, p3.camera.c)) < 1e-6);
        // Flat: Auto is the homography (same draws, same answer).
        assert_eq!(auto, h);
        // Relief of 20 m over ~100 m: Auto falls back to P3P.
        let (obs3, pts3) = scene(&mut rng, &cam, 100);
        let c3 = Correspondences {
            observations: &obs3,
            points: &pts3,
            focal,
        };
        let run3 = |solver| {
            let p = RansacParams {
                solver,
                ..RansacParams::default()
            };
            solve(&c3, &p, &|_| true).unwrap().unwrap()
        };
        assert_eq!(run3(MinimalSolver::Auto), run3(MinimalSolver::P3p));
        // Homography on relief still converges: LO refines in 3D.
        let hr = run3(MinimalSolver::Homography);
        assert!(norm(sub(hr.camera.c, cam.c)) < 1e-3, "{:?}", hr.camera.c);
    }

    #[test]
    fn roots_of_known_quartics() {
        // (x - 1)(x - 2)(x + 3)(x - 0.5) = x^4 - 0.5x^3 - 7x^2 + 9.5x - 3.
        let mut r = real_roots(&[-3.0, 9.5, -7.0, -0.5, 1.0]);
        r.sort_by(f64::total_cmp);
        let want = [-3.0, 0.5, 1.0, 2.0];
        assert_eq!(r.len(), 4);
        for (a, b) in r.iter().zip(want) {
            assert!((a - b).abs() < 1e-9, "{r:?}");
        }
        // x^4 + 1 has no real root; (x^2 + 1)(x - 4) has one.
        assert!(real_roots(&[1.0, 0.0, 0.0, 0.0, 1.0]).is_empty());
        let r = real_roots(&[-4.0, 1.0, -4.0, 1.0, 0.0]);
        assert_eq!(r.len(), 1);
        assert!((r[0] - 4.0).abs() < 1e-9);
    }

    #[test]
    fn p3p_recovers_random_cameras_exactly() {
        let mut rng = SplitMix64::new(11);
        let mut found = 0;
        for _ in 0..200 {
            let cam = random_camera(&mut rng);
            let (obs, pts) = scene(&mut rng, &cam, 3);
            let f = [0, 1, 2].map(|i| unit([obs[i][0], obs[i][1], 1.0]).unwrap());
            let x = [pts[0], pts[1], pts[2]];
            let sols = p3p(f, x);
            assert!(sols.len() <= 4);
            if sols
                .iter()
                .any(|s| rot_err_deg(&s.r, &cam.r) < 1e-4 && norm(sub(s.c, cam.c)) < 1e-5 * 100.0)
            {
                found += 1;
            }
        }
        // Near-degenerate draws can lose a root to conditioning; all but a
        // handful must be exact.
        assert!(found >= 196, "{found} of 200");
    }

    #[test]
    fn ransac_finds_the_pose_among_outliers_and_refines_it() {
        let mut rng = SplitMix64::new(5);
        let cam = random_camera(&mut rng);
        let (mut obs, pts) = scene(&mut rng, &cam, 300);
        let focal = [800.0, 800.0];
        // 1 px noise on all, 60 % replaced by random observations.
        with_outliers(&mut rng, &mut obs, focal);
        let c = Correspondences {
            observations: &obs,
            points: &pts,
            focal,
        };
        let res = solve(&c, &RansacParams::default(), &|_| true)
            .unwrap()
            .unwrap();
        assert!(
            res.inlier_count >= 115 && res.inlier_count <= 125,
            "{}",
            res.inlier_count
        );
        let pos = norm(sub(res.camera.c, cam.c));
        assert!(pos < 0.5, "centre off by {pos}");
        assert!(rot_err_deg(&res.camera.r, &cam.r) < 0.1);
        assert!(res.rmse_px > 0.8 && res.rmse_px < 2.0, "{}", res.rmse_px);
        // The covariance's sigma is of the order of the actual error.
        let s = res.position_sigma();
        assert!(s > pos / 10.0 && s < 2.0, "sigma {s}, error {pos}");
        // Same seed, same answer; a veto that refuses everything: none.
        let again = solve(&c, &RansacParams::default(), &|_| true)
            .unwrap()
            .unwrap();
        assert_eq!(again, res);
        assert!(
            solve(&c, &RansacParams::default(), &|_| false)
                .unwrap()
                .is_none()
        );
        let pose = res.camera.to_pose().unwrap();
        let cc = pose.camera_center();
        assert!(norm(sub(cc, res.camera.c)) < 1e-9);
    }
}

//! The ICP loop: point-to-point (closed form), point-to-plane and GICP
//! (Gauss-Newton), each with optional scale, robust kernels and stopping
//! criteria.

use crate::target::{Target, TargetOptions};
use crate::{Error, Result};
use nalgebra::{DMatrix, DVector, Matrix3, UnitQuaternion, Vector3};
use rayon::prelude::*;
use skyloc_core::pose::{Quat, Sim3};

/// Source points per parallel work item. Fixed (independent of the thread
/// count) so that the partial sums, added in chunk order, are identical on
/// any number of threads.
pub const REDUCTION_CHUNK: usize = 512;

/// Below this ratio of the smallest to the largest eigenvalue of the
/// (Jacobi-scaled) normal equations, or of the second to the first singular
/// value of the point-to-point cross-covariance, the problem is reported as
/// degenerate.
pub const DEGENERACY_RATIO: f64 = 1e-10;

/// The cost minimised.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Sum of squared point distances; closed-form (Umeyama) update.
    PointToPoint,
    /// Sum of squared distances to the target's tangent planes
    /// (Gauss-Newton); needs target normals.
    PointToPlane,
    /// Generalised ICP, plane-to-plane (Segal et al. 2009): Mahalanobis
    /// distance under `C_target + R C_source Rᵀ` (Gauss-Newton); needs
    /// covariances of both clouds.
    Gicp,
}

/// Robust kernel applied as iteratively re-weighted least squares. The
/// parameter is a distance in the clouds' units, applied to the residual
/// distance (point-to-point distance for [`Method::PointToPoint`] and
/// [`Method::Gicp`], point-to-plane distance for [`Method::PointToPlane`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RobustKernel {
    /// Plain least squares.
    None,
    /// Huber: weight `1` below `k`, `k / r` above.
    Huber(f64),
    /// Cauchy: weight `1 / (1 + (r / k)²)`.
    Cauchy(f64),
    /// Tukey biweight: `(1 - (r / k)²)²` below `k`, `0` above.
    Tukey(f64),
}

impl RobustKernel {
    /// The IRLS weight of a residual of magnitude `r >= 0`.
    #[inline]
    pub fn weight(&self, r: f64) -> f64 {
        match *self {
            Self::None => 1.0,
            Self::Huber(k) => {
                if r <= k {
                    1.0
                } else {
                    k / r
                }
            }
            Self::Cauchy(k) => 1.0 / (1.0 + (r / k) * (r / k)),
            Self::Tukey(k) => {
                if r < k {
                    let u = 1.0 - (r / k) * (r / k);
                    u * u
                } else {
                    0.0
                }
            }
        }
    }

    fn param(&self) -> Option<f64> {
        match *self {
            Self::None => None,
            Self::Huber(k) | Self::Cauchy(k) | Self::Tukey(k) => Some(k),
        }
    }
}

/// Parameters of one registration.
#[derive(Debug, Clone, PartialEq)]
pub struct IcpParams {
    /// The cost.
    pub method: Method,
    /// Estimate a similarity (Sim(3), 7 DoF: monocular maps) instead of a
    /// rigid transform.
    pub with_scale: bool,
    /// Pairs farther apart than this (cloud units) are not correspondences.
    pub max_correspondence_distance: f64,
    /// Most iterations (each: one correspondence search and one update).
    pub max_iterations: usize,
    /// Stop ([`StopReason::RelativeChange`]) when, between two iterations,
    /// the inlier RMSE changes by at most this fraction **and** the fitness
    /// by at most [`relative_fitness`](Self::relative_fitness).
    pub relative_rmse: f64,
    /// See [`relative_rmse`](Self::relative_rmse).
    pub relative_fitness: f64,
    /// Stop ([`StopReason::TransformIncrement`]) when an update rotates by
    /// at most this (radians), translates by at most
    /// [`translation_tolerance`](Self::translation_tolerance) and scales by
    /// at most [`scale_tolerance`](Self::scale_tolerance).
    pub rotation_tolerance: f64,
    /// See [`rotation_tolerance`](Self::rotation_tolerance) (cloud units).
    pub translation_tolerance: f64,
    /// See [`rotation_tolerance`](Self::rotation_tolerance) (relative).
    pub scale_tolerance: f64,
    /// Robust kernel.
    pub kernel: RobustKernel,
    /// Record a per-iteration [`IterationTrace`].
    pub trace: bool,
    /// Neighbours for normals/covariances when [`register`] prepares the
    /// clouds.
    pub k_neighbors: usize,
    /// GICP covariance regularisation (eigenvalues `(1, 1, eps)`).
    pub covariance_epsilon: f64,
    /// Drop points at exactly `(0, 0, 0)` when [`register`] prepares the
    /// clouds (non-finite points are always dropped).
    pub drop_exact_zero: bool,
}

impl Default for IcpParams {
    fn default() -> Self {
        Self::new(Method::Gicp)
    }
}

impl IcpParams {
    /// Defaults for `method`: rigid, 1 m correspondence distance, 64
    /// iterations, tolerances 1e-6 relative / 1e-6 rad / 1e-6 units.
    pub fn new(method: Method) -> Self {
        Self {
            method,
            with_scale: false,
            max_correspondence_distance: 1.0,
            max_iterations: 64,
            relative_rmse: 1e-6,
            relative_fitness: 1e-6,
            rotation_tolerance: 1e-6,
            translation_tolerance: 1e-6,
            scale_tolerance: 1e-6,
            kernel: RobustKernel::None,
            trace: false,
            k_neighbors: crate::target::DEFAULT_K_NEIGHBORS,
            covariance_epsilon: crate::preprocess::DEFAULT_COVARIANCE_EPSILON,
            drop_exact_zero: false,
        }
    }

    /// The [`TargetOptions`] this method needs (normals for point-to-plane,
    /// covariances for GICP).
    pub fn target_options(&self) -> TargetOptions {
        TargetOptions {
            k_neighbors: self.k_neighbors,
            covariance_epsilon: self.covariance_epsilon,
            drop_exact_zero: self.drop_exact_zero,
            normals: self.method == Method::PointToPlane,
            covariances: self.method == Method::Gicp,
        }
    }

    /// The [`TargetOptions`] for preparing a *source* (covariances for GICP
    /// only).
    pub fn source_options(&self) -> TargetOptions {
        TargetOptions {
            normals: false,
            ..self.target_options()
        }
    }

    /// Check ranges.
    pub fn validate(&self) -> Result<()> {
        let d = self.max_correspondence_distance;
        if !(d.is_finite() && d > 0.0) {
            return Err(Error::param(format!(
                "max_correspondence_distance must be finite and positive, got {d}"
            )));
        }
        if self.max_iterations == 0 {
            return Err(Error::param("max_iterations must be at least 1"));
        }
        for (name, v) in [
            ("relative_rmse", self.relative_rmse),
            ("relative_fitness", self.relative_fitness),
            ("rotation_tolerance", self.rotation_tolerance),
            ("translation_tolerance", self.translation_tolerance),
            ("scale_tolerance", self.scale_tolerance),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(Error::param(format!(
                    "{name} must be finite and non-negative, got {v}"
                )));
            }
        }
        if let Some(k) = self.kernel.param()
            && !(k.is_finite() && k > 0.0)
        {
            return Err(Error::param(format!(
                "robust kernel parameter must be finite and positive, got {k}"
            )));
        }
        Ok(())
    }
}

/// Why the iteration ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// The last update was below the rotation, translation and scale
    /// tolerances (converged).
    TransformIncrement,
    /// RMSE and fitness changed by less than their relative tolerances
    /// (converged).
    RelativeChange,
    /// `max_iterations` reached without meeting a tolerance (not
    /// converged).
    MaxIterations,
    /// Too few correspondences within the maximum distance to determine an
    /// update (not converged; the transform is the last valid one).
    TooFewCorrespondences,
    /// The correspondences do not determine the transform (e.g. a single
    /// plane for point-to-plane, collinear pairs for point-to-point; not
    /// converged; the transform is the last valid one).
    Degenerate,
}

impl StopReason {
    /// A stable snake_case name (for reports).
    pub fn name(&self) -> &'static str {
        match self {
            Self::TransformIncrement => "transform_increment",
            Self::RelativeChange => "relative_change",
            Self::MaxIterations => "max_iterations",
            Self::TooFewCorrespondences => "too_few_correspondences",
            Self::Degenerate => "degenerate",
        }
    }

    /// True for the reasons that mean convergence.
    pub fn is_converged(&self) -> bool {
        matches!(self, Self::TransformIncrement | Self::RelativeChange)
    }
}

/// One iteration of a traced registration.
#[derive(Debug, Clone, PartialEq)]
pub struct IterationTrace {
    /// 1-based iteration number.
    pub iteration: usize,
    /// Correspondences found at the start of the iteration.
    pub correspondences: usize,
    /// Inlier fraction of the source at the start of the iteration.
    pub fitness: f64,
    /// Inlier RMSE (point-to-point distance) at the start of the iteration.
    pub inlier_rmse: f64,
    /// Rotation of this iteration's update (radians).
    pub rotation_increment: f64,
    /// Translation of this iteration's update (cloud units).
    pub translation_increment: f64,
    /// Relative scale change of this iteration's update.
    pub scale_increment: f64,
    /// The transform after the update.
    pub transform: Sim3,
}

/// The outcome of a registration.
///
/// `transform` maps source points into the target frame: `y = s R x + t`.
/// `fitness`, `inlier_rmse` and `correspondences` are those of the last
/// correspondence search (at the transform before the last update, which
/// is below the tolerances when converged).
#[derive(Debug, Clone, PartialEq)]
pub struct IcpResult {
    /// Source-to-target similarity (`scale == 1` unless `with_scale`).
    pub transform: Sim3,
    /// The same as a row-major 4 x 4 matrix `[[s R, t], [0, 0, 0, 1]]`.
    pub matrix: [[f64; 4]; 4],
    /// The scale `s`.
    pub scale: f64,
    /// Inlier fraction: correspondences / usable source points.
    pub fitness: f64,
    /// RMSE of the point-to-point distances of the correspondences.
    pub inlier_rmse: f64,
    /// Number of correspondences (source points with a target point within
    /// the maximum distance).
    pub correspondences: usize,
    /// Iterations run (updates computed).
    pub iterations: usize,
    /// Which criterion ended the iteration.
    pub stop_reason: StopReason,
    /// True when a tolerance criterion fired (`stop_reason.is_converged()`).
    pub converged: bool,
    /// Usable source points.
    pub source_points: usize,
    /// Usable target points.
    pub target_points: usize,
    /// Per-iteration trace (empty unless `params.trace`).
    pub trace: Vec<IterationTrace>,
}

/// Internal transform between the *centred* clouds.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Xf {
    pub s: f64,
    pub q: UnitQuaternion<f64>,
    pub t: Vector3<f64>,
}

impl Xf {
    /// From a Sim3 between the original frames.
    pub fn from_sim3(sim: &Sim3, c_src: [f64; 3], c_tgt: [f64; 3]) -> Self {
        let r = sim.rotation().to_array();
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(r[0], r[1], r[2], r[3]));
        let s = sim.scale();
        let cs = Vector3::from(c_src);
        let t = s * (q * cs) + Vector3::from(sim.translation()) - Vector3::from(c_tgt);
        Self { s, q, t }
    }

    /// Back to a Sim3 between the original frames.
    pub fn to_sim3(self, c_src: [f64; 3], c_tgt: [f64; 3]) -> Result<Sim3> {
        let cs = Vector3::from(c_src);
        let t = self.t - self.s * (self.q * cs) + Vector3::from(c_tgt);
        let q = Quat::new(self.q.w, self.q.i, self.q.j, self.q.k)?;
        Ok(Sim3::new(self.s, q, [t.x, t.y, t.z])?)
    }
}

/// Partial sums of one chunk.
#[derive(Debug, Clone)]
struct Acc {
    inliers: usize,
    sq_err: f64,
    /// Gauss-Newton normal equations (7 DoF; the 6-DoF problem uses the
    /// top-left block).
    h: [[f64; 7]; 7],
    b: [f64; 7],
    /// Point-to-point weighted moments.
    sw: f64,
    sx: Vector3<f64>,
    sy: Vector3<f64>,
    syx: Matrix3<f64>,
    sxx: f64,
}

impl Acc {
    fn zero() -> Self {
        Self {
            inliers: 0,
            sq_err: 0.0,
            h: [[0.0; 7]; 7],
            b: [0.0; 7],
            sw: 0.0,
            sx: Vector3::zeros(),
            sy: Vector3::zeros(),
            syx: Matrix3::zeros(),
            sxx: 0.0,
        }
    }

    fn add(&mut self, o: &Acc) {
        self.inliers += o.inliers;
        self.sq_err += o.sq_err;
        for (hr, or) in self.h.iter_mut().zip(&o.h) {
            for (a, b) in hr.iter_mut().zip(or) {
                *a += b;
            }
        }
        for (a, b) in self.b.iter_mut().zip(&o.b) {
            *a += b;
        }
        self.sw += o.sw;
        self.sx += o.sx;
        self.sy += o.sy;
        self.syx += o.syx;
        self.sxx += o.sxx;
    }
}

/// One correspondence pass at `xf` with the method's accumulation; the
/// normal equations have 7 unknowns with scale, else 6.
#[allow(clippy::too_many_arguments)]
fn accumulate(
    src: &Target,
    tgt: &Target,
    xf: &Xf,
    method: Method,
    max_d2: f64,
    kernel: RobustKernel,
    with_scale: bool,
    hints: &mut [u32],
) -> Acc {
    if with_scale {
        accumulate_dof::<7>(src, tgt, xf, method, max_d2, kernel, hints)
    } else {
        accumulate_dof::<6>(src, tgt, xf, method, max_d2, kernel, hints)
    }
}

/// [`accumulate`] for `D` unknowns (upper triangle of `H` only).
///
/// `hints[i]` is source point `i`'s previous match (tree-order position in
/// the target, `u32::MAX` for none); it seeds the search and is updated.
#[allow(clippy::needless_range_loop)] // index loops read as the matrix algebra
fn accumulate_dof<const D: usize>(
    src: &Target,
    tgt: &Target,
    xf: &Xf,
    method: Method,
    max_d2: f64,
    kernel: RobustKernel,
    hints: &mut [u32],
) -> Acc {
    let r = xf.q.to_rotation_matrix().into_inner();
    let sr = xf.s * r;
    let t = xf.t;
    let src_pts = src.tree.points_in_tree_order();
    let tgt_pts = tgt.tree.points_in_tree_order();
    let src_covs = src.covariances.as_deref();
    let tgt_covs = tgt.covariances.as_deref();
    let tgt_normals = tgt.normals.as_deref();
    let partial: Vec<Acc> = src_pts
        .par_chunks(REDUCTION_CHUNK)
        .zip(hints.par_chunks_mut(REDUCTION_CHUNK))
        .enumerate()
        .map(|(ci, (chunk, hint_chunk))| {
            let mut acc = Acc::zero();
            let base = ci * REDUCTION_CHUNK;
            for (k, (x, hint)) in chunk.iter().zip(hint_chunk.iter_mut()).enumerate() {
                let xv = Vector3::new(x[0], x[1], x[2]);
                let p = sr * xv + t;
                let pa = [p.x, p.y, p.z];
                let found = tgt.tree.nearest_pos_hinted(&pa, max_d2, *hint);
                *hint = found.map_or(u32::MAX, |(j, _)| j as u32);
                let Some((j, d2)) = found else {
                    continue;
                };
                acc.inliers += 1;
                acc.sq_err += d2;
                let qa = tgt_pts[j];
                let q = Vector3::new(qa[0], qa[1], qa[2]);
                match method {
                    Method::PointToPoint => {
                        let w = kernel.weight(d2.sqrt());
                        if w <= 0.0 {
                            continue;
                        }
                        acc.sw += w;
                        acc.sx += w * xv;
                        acc.sy += w * q;
                        acc.syx += w * q * xv.transpose();
                        acc.sxx += w * xv.norm_squared();
                    }
                    Method::PointToPlane => {
                        let Some(na) = tgt_normals.and_then(|n| n.get(j)) else {
                            continue;
                        };
                        let n = Vector3::new(na[0], na[1], na[2]);
                        if n == Vector3::zeros() {
                            continue;
                        }
                        let res = n.dot(&(p - q));
                        let w = kernel.weight(res.abs());
                        if w <= 0.0 {
                            continue;
                        }
                        let pxn = p.cross(&n);
                        let jac = [pxn.x, pxn.y, pxn.z, n.x, n.y, n.z, n.dot(&p)];
                        for a in 0..D {
                            let wa = w * jac[a];
                            for c in a..D {
                                acc.h[a][c] += wa * jac[c];
                            }
                            acc.b[a] += wa * res;
                        }
                    }
                    Method::Gicp => {
                        let (Some(cs), Some(ct)) = (
                            src_covs.and_then(|c| c.get(base + k)),
                            tgt_covs.and_then(|c| c.get(j)),
                        ) else {
                            continue;
                        };
                        let c = ct + r * cs * r.transpose();
                        let Some(m) = c.try_inverse() else {
                            continue;
                        };
                        let e = p - q;
                        let w = kernel.weight(d2.sqrt());
                        if w <= 0.0 {
                            continue;
                        }
                        // Columns of J = [-[p]x, I, p] and of (w M) J.
                        let wm = w * m;
                        let cols = [
                            Vector3::new(0.0, -p.z, p.y),
                            Vector3::new(p.z, 0.0, -p.x),
                            Vector3::new(-p.y, p.x, 0.0),
                            Vector3::x(),
                            Vector3::y(),
                            Vector3::z(),
                            p,
                        ];
                        let mcols = [
                            wm * cols[0],
                            wm * cols[1],
                            wm * cols[2],
                            wm.column(0).into_owned(),
                            wm.column(1).into_owned(),
                            wm.column(2).into_owned(),
                            wm * p,
                        ];
                        for a in 0..D {
                            for c in a..D {
                                acc.h[a][c] += cols[a].dot(&mcols[c]);
                            }
                            acc.b[a] += mcols[a].dot(&e);
                        }
                    }
                }
            }
            acc
        })
        .collect();
    let mut total = Acc::zero();
    for a in &partial {
        total.add(a);
    }
    total
}

/// Outcome of one update.
enum Update {
    Step {
        xf: Xf,
        rot: f64,
        trans: f64,
        scale: f64,
    },
    Degenerate,
}

/// Closed-form weighted Umeyama from the moments.
fn umeyama_update(acc: &Acc, old: &Xf, with_scale: bool) -> Update {
    if !(acc.sw > 0.0) {
        return Update::Degenerate;
    }
    let mx = acc.sx / acc.sw;
    let my = acc.sy / acc.sw;
    let cov = acc.syx / acc.sw - my * mx.transpose();
    let var_x = acc.sxx / acc.sw - mx.norm_squared();
    let svd = cov.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Update::Degenerate;
    };
    let d = svd.singular_values;
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| d[b].total_cmp(&d[a]));
    let (dmax, dmid, dmin_idx) = (d[order[0]], d[order[1]], order[2]);
    if !(dmax > 0.0) || dmid <= DEGENERACY_RATIO * dmax || (with_scale && !(var_x > 0.0)) {
        return Update::Degenerate;
    }
    let mut sdiag = Vector3::new(1.0, 1.0, 1.0);
    if u.determinant() * vt.determinant() < 0.0 {
        sdiag[dmin_idx] = -1.0;
    }
    let r = u * Matrix3::from_diagonal(&sdiag) * vt;
    let s = if with_scale {
        (d.component_mul(&sdiag)).sum() / var_x
    } else {
        1.0
    };
    if !(s.is_finite() && s > 0.0) {
        return Update::Degenerate;
    }
    let rot = nalgebra::Rotation3::from_matrix_unchecked(r);
    let q = UnitQuaternion::from_rotation_matrix(&rot);
    let t = my - s * (q * mx);
    if !t.iter().all(|v| v.is_finite()) {
        return Update::Degenerate;
    }
    let new = Xf { s, q, t };
    Update::Step {
        rot: (q * old.q.inverse()).angle(),
        trans: (t - old.t).norm(),
        scale: (s / old.s - 1.0).abs(),
        xf: new,
    }
}

/// Gauss-Newton step `H δ = -b` with `δ = (ω, v, σ)` (left perturbation:
/// `p ← e^σ exp(ω) p + v`).
fn gauss_newton_update(acc: &Acc, old: &Xf, with_scale: bool) -> Update {
    let n = if with_scale { 7 } else { 6 };
    let h = DMatrix::from_fn(n, n, |i, j| if i <= j { acc.h[i][j] } else { acc.h[j][i] });
    let b = DVector::from_fn(n, |i, _| acc.b[i]);
    // Degeneracy on the Jacobi-scaled system (units differ per block).
    let diag: Vec<f64> = (0..n).map(|i| h[(i, i)]).collect();
    if diag.iter().any(|d| !(*d > 0.0 && d.is_finite())) {
        return Update::Degenerate;
    }
    let scaled = DMatrix::from_fn(n, n, |i, j| h[(i, j)] / (diag[i] * diag[j]).sqrt());
    let eig = scaled.symmetric_eigenvalues();
    let emax = eig.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let emin = eig.iter().cloned().fold(f64::INFINITY, f64::min);
    if !(emax > 0.0) || emin <= DEGENERACY_RATIO * emax {
        return Update::Degenerate;
    }
    let Some(chol) = nalgebra::Cholesky::new(h) else {
        return Update::Degenerate;
    };
    let delta = -chol.solve(&b);
    if !delta.iter().all(|v| v.is_finite()) {
        return Update::Degenerate;
    }
    let w = Vector3::new(delta[0], delta[1], delta[2]);
    let v = Vector3::new(delta[3], delta[4], delta[5]);
    let sigma = if with_scale { delta[6] } else { 0.0 };
    let dq = UnitQuaternion::from_scaled_axis(w);
    let es = sigma.exp();
    let xf = Xf {
        s: es * old.s,
        q: dq * old.q,
        t: es * (dq * old.t) + v,
    };
    Update::Step {
        xf,
        rot: w.norm(),
        trans: v.norm(),
        scale: (es - 1.0).abs(),
    }
}

fn check_method_inputs(src: &Target, tgt: &Target, params: &IcpParams) -> Result<()> {
    match params.method {
        Method::PointToPoint => {}
        Method::PointToPlane => {
            if !tgt.has_normals() {
                return Err(Error::param(
                    "point-to-plane needs a target prepared with normals",
                ));
            }
        }
        Method::Gicp => {
            if !tgt.has_covariances() || !src.has_covariances() {
                return Err(Error::param(
                    "GICP needs source and target prepared with covariances",
                ));
            }
        }
    }
    Ok(())
}

/// Register `source` points to a prepared `target`: the similarity (rigid
/// unless `params.with_scale`) mapping source into target, starting from
/// `init` (identity when `None`).
///
/// The source is prepared here (non-finite points dropped; covariances for
/// GICP). Errors on invalid parameters or fewer than 3 usable source
/// points; problems during the iteration end it with
/// `converged == false` (see [`StopReason`]).
pub fn register(
    source: &[[f64; 3]],
    target: &Target,
    params: &IcpParams,
    init: Option<&Sim3>,
) -> Result<IcpResult> {
    params.validate()?;
    let src = Target::new(source, &params.source_options()).map_err(|e| match e {
        Error::TooFewPoints { count, needed, .. } => Error::TooFewPoints {
            what: "source",
            count,
            needed,
        },
        other => other,
    })?;
    register_prepared(&src, target, params, init)
}

/// [`register`] with both clouds prepared (e.g. to register the same source
/// against several targets, or both ways).
pub fn register_prepared(
    source: &Target,
    target: &Target,
    params: &IcpParams,
    init: Option<&Sim3>,
) -> Result<IcpResult> {
    params.validate()?;
    check_method_inputs(source, target, params)?;
    let (cs, ct) = (source.center, target.center);
    let mut xf = Xf::from_sim3(&init.copied().unwrap_or_default(), cs, ct);
    let max_d = params.max_correspondence_distance;
    let max_d2 = max_d * max_d;
    let min_corr = match params.method {
        Method::PointToPoint | Method::Gicp => 3,
        Method::PointToPlane => {
            if params.with_scale {
                7
            } else {
                6
            }
        }
    };
    let n_src = source.len();
    let mut stop = StopReason::MaxIterations;
    let mut iterations = 0;
    let mut trace = Vec::new();
    let (mut fitness, mut rmse, mut corr) = (0.0, 0.0, 0usize);
    let mut prev: Option<(f64, f64)> = None;
    let mut hints = vec![u32::MAX; n_src];
    for it in 0..params.max_iterations {
        let acc = accumulate(
            source,
            target,
            &xf,
            params.method,
            max_d2,
            params.kernel,
            params.with_scale,
            &mut hints,
        );
        corr = acc.inliers;
        fitness = corr as f64 / n_src.max(1) as f64;
        rmse = if corr > 0 {
            (acc.sq_err / corr as f64).sqrt()
        } else {
            0.0
        };
        if corr < min_corr {
            stop = StopReason::TooFewCorrespondences;
            break;
        }
        let update = match params.method {
            Method::PointToPoint => umeyama_update(&acc, &xf, params.with_scale),
            Method::PointToPlane | Method::Gicp => {
                gauss_newton_update(&acc, &xf, params.with_scale)
            }
        };
        let Update::Step {
            xf: new,
            rot,
            trans,
            scale,
        } = update
        else {
            stop = StopReason::Degenerate;
            break;
        };
        xf = new;
        iterations = it + 1;
        if params.trace {
            trace.push(IterationTrace {
                iteration: iterations,
                correspondences: corr,
                fitness,
                inlier_rmse: rmse,
                rotation_increment: rot,
                translation_increment: trans,
                scale_increment: scale,
                transform: xf.to_sim3(cs, ct)?,
            });
        }
        if rot <= params.rotation_tolerance
            && trans <= params.translation_tolerance
            && scale <= params.scale_tolerance
        {
            stop = StopReason::TransformIncrement;
            break;
        }
        if let Some((pf, pr)) = prev
            && (fitness - pf).abs() <= params.relative_fitness * pf.max(f64::MIN_POSITIVE)
            && (rmse - pr).abs() <= params.relative_rmse * pr.max(f64::MIN_POSITIVE)
        {
            stop = StopReason::RelativeChange;
            break;
        }
        prev = Some((fitness, rmse));
    }
    // No update computed: hand back the initial transform exactly (not its
    // round trip through the centred frames).
    let transform = match (iterations, init) {
        (0, Some(i)) => *i,
        (0, None) => Sim3::identity(),
        _ => xf.to_sim3(cs, ct)?,
    };
    Ok(IcpResult {
        matrix: transform.to_matrix4(),
        scale: transform.scale(),
        transform,
        fitness,
        inlier_rmse: rmse,
        correspondences: corr,
        iterations,
        stop_reason: stop,
        converged: stop.is_converged(),
        source_points: n_src,
        target_points: target.len(),
        trace,
    })
}

/// Fitness and inlier RMSE of `source` under `transform` against `target`
/// (no iteration): `(fitness, inlier_rmse, correspondences)`.
pub fn evaluate(
    source: &[[f64; 3]],
    target: &Target,
    transform: &Sim3,
    max_correspondence_distance: f64,
) -> Result<(f64, f64, usize)> {
    let d = max_correspondence_distance;
    if !(d.is_finite() && d > 0.0) {
        return Err(Error::param(format!(
            "max_correspondence_distance must be finite and positive, got {d}"
        )));
    }
    let src = Target::new(
        source,
        &TargetOptions {
            normals: false,
            covariances: false,
            ..TargetOptions::default()
        },
    )?;
    let xf = Xf::from_sim3(transform, src.center, target.center);
    let acc = accumulate(
        &src,
        target,
        &xf,
        Method::PointToPoint,
        d * d,
        RobustKernel::None,
        false,
        &mut vec![u32::MAX; src.len()],
    );
    let n = acc.inliers;
    let rmse = if n > 0 {
        (acc.sq_err / n as f64).sqrt()
    } else {
        0.0
    };
    Ok((n as f64 / src.len() as f64, rmse, n))
}

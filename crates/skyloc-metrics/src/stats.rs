//! Error statistics and trajectory metrics (ATE after SE(3)/Sim(3) Umeyama
//! alignment, RPE over a frame gap).

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;
use skyloc_core::pose::{Pose, Quat, Sim3};

use crate::{Error, Result};

/// Median as numpy computes it (mean of the two middle values for an even
/// count); `None` for an empty slice. Infinities sort last; NaN is an
/// input error the callers exclude.
pub fn median(v: &[f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let n = s.len();
    let hi = *s.get(n / 2)?;
    if n % 2 == 1 {
        Some(hi)
    } else {
        let lo = *s.get(n / 2 - 1)?;
        Some(if lo == hi { lo } else { (lo + hi) / 2.0 })
    }
}

/// Summary statistics of per-frame errors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct ErrorStats {
    /// Number of values.
    pub count: usize,
    /// `sqrt(mean(e^2))`.
    pub rmse: f64,
    /// Mean.
    pub mean: f64,
    /// Median (numpy).
    pub median: f64,
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
    /// Population standard deviation (divide by n; numpy's default `ddof=0`).
    pub std_population: f64,
    /// Sample standard deviation (divide by n-1; NaN for one value, null
    /// in JSON).
    #[schemars(with = "Option<f64>")]
    pub std_sample: f64,
}

/// Statistics of `e`; errors when empty or a value is not finite.
pub fn error_stats(e: &[f64]) -> Result<ErrorStats> {
    if e.is_empty() {
        return Err(Error::invalid("no error values"));
    }
    if let Some(i) = e.iter().position(|x| !x.is_finite()) {
        return Err(Error::invalid(format!("error value {i} is not finite")));
    }
    let n = e.len() as f64;
    let mean = e.iter().sum::<f64>() / n;
    let ss: f64 = e.iter().map(|x| (x - mean).powi(2)).sum();
    Ok(ErrorStats {
        count: e.len(),
        rmse: (e.iter().map(|x| x * x).sum::<f64>() / n).sqrt(),
        mean,
        median: median(e).unwrap_or(f64::NAN),
        min: e.iter().copied().fold(f64::INFINITY, f64::min),
        max: e.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        std_population: (ss / n).sqrt(),
        std_sample: if e.len() > 1 {
            (ss / (n - 1.0)).sqrt()
        } else {
            f64::NAN
        },
    })
}

/// Umeyama (1991) alignment: the `Sim3` `T` minimising
/// `sum |dst_i - T(src_i)|^2`; with `with_scale = false` the scale is 1
/// (SE(3)). Needs at least 3 non-collinear points.
pub fn umeyama(src: &[[f64; 3]], dst: &[[f64; 3]], with_scale: bool) -> Result<Sim3> {
    const MIN_POINTS: usize = 3;
    const DEGENERATE: f64 = 1e-12;
    if src.len() != dst.len() || src.len() < MIN_POINTS {
        return Err(Error::invalid(format!(
            "umeyama needs equal point counts >= {MIN_POINTS} (got {} and {})",
            src.len(),
            dst.len()
        )));
    }
    let n = src.len() as f64;
    let v = |p: &[f64; 3]| Vector3::new(p[0], p[1], p[2]);
    let mu_s = src.iter().map(v).sum::<Vector3<f64>>() / n;
    let mu_d = dst.iter().map(v).sum::<Vector3<f64>>() / n;
    let mut cov = Matrix3::zeros();
    let mut var_s = 0.0;
    for (a, b) in src.iter().zip(dst) {
        let xs = v(a) - mu_s;
        let xd = v(b) - mu_d;
        cov += xd * xs.transpose();
        var_s += xs.norm_squared();
    }
    cov /= n;
    var_s /= n;
    let svd = cov.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return Err(Error::invalid("umeyama: SVD failed"));
    };
    let mut sgn = Matrix3::identity();
    if (u.determinant() * vt.determinant()) < 0.0 {
        sgn[(2, 2)] = -1.0;
    }
    let sv = svd.singular_values;
    // rank check: the two largest singular values must be nonzero
    let mut sorted = [sv[0], sv[1], sv[2]];
    sorted.sort_by(|a, b| b.total_cmp(a));
    if sorted[1] <= DEGENERATE * sorted[0].max(DEGENERATE) || var_s <= DEGENERATE {
        return Err(Error::invalid(
            "umeyama: points are collinear or coincident",
        ));
    }
    let r = u * sgn * vt;
    let s = if with_scale {
        (0..3).map(|i| sv[i] * sgn[(i, i)]).sum::<f64>() / var_s
    } else {
        1.0
    };
    let t = mu_d - s * r * mu_s;
    let m = [
        [r[(0, 0)], r[(0, 1)], r[(0, 2)]],
        [r[(1, 0)], r[(1, 1)], r[(1, 2)]],
        [r[(2, 0)], r[(2, 1)], r[(2, 2)]],
    ];
    let q = Quat::from_matrix_nearest(&m).map_err(|e| Error::invalid(e.to_string()))?;
    Sim3::new(s, q, [t[0], t[1], t[2]]).map_err(|e| Error::invalid(e.to_string()))
}

/// Absolute trajectory error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Ate {
    /// The alignment applied to the estimate.
    pub scale: f64,
    /// Statistics of `|gt_i - T(est_i)|` (metres).
    pub position: ErrorStats,
}

/// ATE of estimated positions against ground truth after Umeyama alignment
/// (`with_scale`: Sim(3), else SE(3)).
pub fn ate(gt: &[[f64; 3]], est: &[[f64; 3]], with_scale: bool) -> Result<(Sim3, Ate)> {
    let t = umeyama(est, gt, with_scale)?;
    let e: Vec<f64> = est
        .iter()
        .zip(gt)
        .map(|(p, g)| {
            let q = t.transform_point(*p);
            ((q[0] - g[0]).powi(2) + (q[1] - g[1]).powi(2) + (q[2] - g[2]).powi(2)).sqrt()
        })
        .collect();
    Ok((
        t,
        Ate {
            scale: t.scale(),
            position: error_stats(&e)?,
        },
    ))
}

/// Relative pose error over a frame gap.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Rpe {
    /// Frame gap.
    pub delta: usize,
    /// Translational error of the relative motions (metres).
    pub translation: ErrorStats,
    /// Rotational error of the relative motions (degrees).
    pub rotation_deg: ErrorStats,
}

/// RPE (Sturm et al. 2012) of world-to-camera poses: with camera-to-world
/// `Q_i` (ground truth) and `P_i` (estimate), `E_i = (Q_i^-1 Q_{i+d})^-1
/// (P_i^-1 P_{i+d})`; reports `|trans(E_i)|` and `angle(E_i)`.
pub fn rpe(gt: &[Pose], est: &[Pose], delta: usize) -> Result<Rpe> {
    if gt.len() != est.len() {
        return Err(Error::invalid("rpe: trajectories differ in length"));
    }
    if delta == 0 || delta >= gt.len() {
        return Err(Error::invalid(format!(
            "rpe: gap {delta} needs 1 <= gap < {}",
            gt.len()
        )));
    }
    let mut te = Vec::new();
    let mut re = Vec::new();
    for i in 0..gt.len() - delta {
        let (q0, q1) = (gt[i].inverse(), gt[i + delta].inverse());
        let (p0, p1) = (est[i].inverse(), est[i + delta].inverse());
        let rel_gt = q0.inverse().compose(&q1);
        let rel_est = p0.inverse().compose(&p1);
        let e = rel_gt.inverse().compose(&rel_est);
        let t = e.translation;
        te.push((t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt());
        re.push(e.rotation.angle().to_degrees());
    }
    Ok(Rpe {
        delta,
        translation: error_stats(&te)?,
        rotation_deg: error_stats(&re)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_by_hand() {
        let s = error_stats(&[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert_eq!(s.mean, 2.5);
        assert_eq!(s.median, 2.5);
        assert_eq!(s.max, 4.0);
        assert!((s.rmse - 7.5f64.sqrt()).abs() < 1e-15);
        assert!((s.std_population - 1.25f64.sqrt()).abs() < 1e-15);
        assert!((s.std_sample - (5.0f64 / 3.0).sqrt()).abs() < 1e-15);
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[1.0, f64::INFINITY]), Some(f64::INFINITY));
        assert!(error_stats(&[]).is_err());
    }

    #[test]
    fn umeyama_recovers_sim3() {
        let q = Quat::from_axis_and_angle([0.3, -0.5, 0.8], 0.7).unwrap();
        let t = Sim3::new(2.5, q, [1.0, -2.0, 3.0]).unwrap();
        let src: Vec<[f64; 3]> = (0..20)
            .map(|i| {
                let f = i as f64;
                [f.sin() * 3.0, (f * 0.7).cos() * 2.0, f * 0.1]
            })
            .collect();
        let dst: Vec<[f64; 3]> = src.iter().map(|p| t.transform_point(*p)).collect();
        let (est, a) = ate(&dst, &src, true).unwrap();
        assert!((est.scale() - 2.5).abs() < 1e-9);
        assert!(a.position.max < 1e-9);
        assert!(est.rotation().angle_to(&q) < 1e-9);
        // SE(3) alignment cannot absorb the scale
        let (_, a3) = ate(&dst, &src, false).unwrap();
        assert!(a3.position.rmse > 0.1);
        let line: Vec<[f64; 3]> = (0..5).map(|i| [i as f64, 0.0, 0.0]).collect();
        assert!(umeyama(&line, &line, true).is_err());
    }

    #[test]
    fn rpe_by_hand() {
        // GT: camera moves 1 m along world x per frame; the estimate moves 1.1 m.
        let gt: Vec<Pose> = (0..5)
            .map(|i| Pose::from_rotation_and_center(Quat::IDENTITY, [i as f64, 0.0, 0.0]))
            .collect();
        let est: Vec<Pose> = (0..5)
            .map(|i| Pose::from_rotation_and_center(Quat::IDENTITY, [1.1 * i as f64, 0.0, 0.0]))
            .collect();
        let r = rpe(&gt, &est, 2).unwrap();
        assert_eq!(r.translation.count, 3);
        assert!((r.translation.mean - 0.2).abs() < 1e-12);
        assert!(r.rotation_deg.max < 1e-9);
        assert!(rpe(&gt, &est, 5).is_err());
    }
}

//! Two-camera rigs and sequences: the seed's evaluation modification
//! (spec-metrics section 3) and a simulation of its set-up.
//!
//! # Fusion rule ([`fuse_rig`])
//!
//! The vehicle frame is the left camera. With the rig extrinsics
//! `T_rl` (`x_right = T_rl x_left`), a right-camera estimate `P_r`
//! (world-to-right) implies the left pose `T_rl^-1 ∘ P_r`.
//! * both localised: rotation = chordal (sign-aligned, normalised
//!   quaternion) mean of the left estimate and the moved right estimate;
//!   centre = mean of the two centres;
//! * only one localised: that pose (moved to the left camera for the right);
//! * neither: the vehicle fails.
//!
//! # Sequence variant ([`fill_sequence`])
//!
//! A frame whose vehicle pose is missing, with both immediate neighbours
//! localised, gets the midpoint of the neighbours ([`Pose::interpolate`]
//! at 0.5: slerp rotation, linear centre). Nothing else changes (no
//! smoothing of localised frames).

use serde::Serialize;
use skyloc_core::pose::{Pose, Quat};

use crate::pose::{Comparison, Threshold, evaluate_poses};
use crate::{Error, Result};

/// Vehicle pose of one frame from the two cameras' estimates.
pub fn fuse_rig(left: Option<&Pose>, right: Option<&Pose>, right_from_left: &Pose) -> Option<Pose> {
    let moved = right.map(|r| right_from_left.inverse().compose(r));
    match (left, moved) {
        (None, None) => None,
        (Some(l), None) => Some(*l),
        (None, Some(r)) => Some(r),
        (Some(l), Some(r)) => {
            let a = l.rotation.to_array();
            let mut b = r.rotation.to_array();
            let dot: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
            if dot < 0.0 {
                b.iter_mut().for_each(|v| *v = -*v);
            }
            let q =
                Quat::new(a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3]).unwrap_or(l.rotation);
            let (cl, cr) = (l.camera_center(), r.camera_center());
            let c = [
                (cl[0] + cr[0]) / 2.0,
                (cl[1] + cr[1]) / 2.0,
                (cl[2] + cr[2]) / 2.0,
            ];
            Some(Pose::from_rotation_and_center(q, c))
        }
    }
}

/// The `_seq` variant: fills single missing frames from their neighbours.
pub fn fill_sequence(vehicle: &[Option<Pose>]) -> Vec<Option<Pose>> {
    (0..vehicle.len())
        .map(|i| match vehicle.get(i).copied().flatten() {
            Some(p) => Some(p),
            None => {
                let prev = i
                    .checked_sub(1)
                    .and_then(|j| vehicle.get(j).copied().flatten());
                let next = vehicle.get(i + 1).copied().flatten();
                match (prev, next) {
                    (Some(a), Some(b)) => Some(a.interpolate(&b, 0.5)),
                    _ => None,
                }
            }
        })
        .collect()
}

/// Route shape of the simulation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub enum Route {
    /// Straight line along world x.
    Straight,
    /// Circular arc of this radius (m), equal arc spacing.
    Curved(f64),
}

/// Simulation set-up (defaults = the seed's: 1.5 m cameras, 0.5 m spacing,
/// 70 % per-camera success).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct RigSimConfig {
    /// Acquisition points.
    pub points: usize,
    /// Spacing along the route (m).
    pub spacing_m: f64,
    /// Camera height above ground (m).
    pub height_m: f64,
    /// Left-right baseline (m).
    pub baseline_m: f64,
    /// Probability that one camera localises.
    pub success_rate: f64,
    /// Our noise model: horizontal position error of one localised camera,
    /// isotropic Gaussian with this sigma per axis (m); the vertical error
    /// and orientation errors are zero ("negligible").
    pub sigma_m: f64,
    /// Seed of the deterministic generator.
    pub seed: u64,
}

impl Default for RigSimConfig {
    fn default() -> Self {
        Self {
            points: 2000,
            spacing_m: 0.5,
            height_m: 1.5,
            baseline_m: 0.5,
            success_rate: 0.7,
            sigma_m: 0.3,
            seed: 1,
        }
    }
}

/// One row of the simulation table.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct RigSimRow {
    /// Route.
    pub route: Route,
    /// "current" (left camera only), "rig" (fusion), "rig_seq" (fusion + sequence).
    pub method: String,
    /// Percent of frames within each threshold.
    pub percent: Vec<f64>,
}

struct Rng(u64);
impl Rng {
    fn next_f64(&mut self) -> f64 {
        // xorshift64*
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn gauss(&mut self) -> f64 {
        let u = self.next_f64().max(f64::MIN_POSITIVE);
        let v = self.next_f64();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// Camera looking along the route direction `(dx, dy)` (forward), image y
/// down = world -z: rows of R are the camera axes in world coordinates.
fn camera_pose(center: [f64; 3], dx: f64, dy: f64) -> Result<Pose> {
    let fwd = [dx, dy, 0.0];
    let right = [dy, -dx, 0.0];
    let down = [0.0, 0.0, -1.0];
    Pose::from_camera_center(&[right, down, fwd], center).map_err(|e| Error::invalid(e.to_string()))
}

/// Runs the simulation for a route; rows: current, rig, rig_seq.
pub fn simulate(
    route: Route,
    cfg: &RigSimConfig,
    thresholds: &[Threshold],
) -> Result<Vec<RigSimRow>> {
    let mut rng = Rng(cfg.seed.max(1));
    let half = cfg.baseline_m / 2.0;
    let mut gt_l = Vec::new();
    let mut est_l = Vec::new();
    let mut est_r = Vec::new();
    let mut rigs = Vec::new();
    for i in 0..cfg.points {
        let s = i as f64 * cfg.spacing_m;
        let (c, dx, dy) = match route {
            Route::Straight => ([s, 0.0], 1.0, 0.0),
            Route::Curved(r) => {
                let a = s / r;
                ([r * a.sin(), r * (1.0 - a.cos())], a.cos(), a.sin())
            }
        };
        // left camera at -baseline/2 along the camera's x (right) axis
        let cl = [c[0] - half * dy, c[1] + half * dx, cfg.height_m];
        let cr = [c[0] + half * dy, c[1] - half * dx, cfg.height_m];
        let pl = camera_pose(cl, dx, dy)?;
        let pr = camera_pose(cr, dx, dy)?;
        rigs.push(pr.compose(&pl.inverse()));
        let noisy = |p: &Pose, c: [f64; 3], rng: &mut Rng| {
            let ok = rng.next_f64() < cfg.success_rate;
            let (ex, ey) = (rng.gauss() * cfg.sigma_m, rng.gauss() * cfg.sigma_m);
            ok.then(|| Pose::from_rotation_and_center(p.rotation, [c[0] + ex, c[1] + ey, c[2]]))
        };
        est_l.push(noisy(&pl, cl, &mut rng));
        est_r.push(noisy(&pr, cr, &mut rng));
        gt_l.push(pl);
    }
    let fused: Vec<Option<Pose>> = est_l
        .iter()
        .zip(&est_r)
        .zip(&rigs)
        .map(|((l, r), rig)| fuse_rig(l.as_ref(), r.as_ref(), rig))
        .collect();
    let seq = fill_sequence(&fused);
    let row = |name: &str, est: &[Option<Pose>]| -> Result<RigSimRow> {
        let errs = crate::pose::pose_errors_indexed(&gt_l, est);
        let m = evaluate_poses(&errs, thresholds, Comparison::Strict)?;
        Ok(RigSimRow {
            route,
            method: name.to_string(),
            percent: m.recall.iter().map(|r| r.percent).collect(),
        })
    };
    Ok(vec![
        row("current", &est_l)?,
        row("rig", &fused)?,
        row("rig_seq", &seq)?,
    ])
}

/// Markdown table in the seed's layout (route, method, thresholds).
pub fn rig_sim_markdown(rows: &[RigSimRow], thresholds: &[Threshold]) -> String {
    let th: Vec<String> = thresholds
        .iter()
        .map(|t| format!("{}m/{}°", t.meters, t.degrees))
        .collect();
    let mut s = format!("| route | method | {} |\n|---|---|---|\n", th.join(" / "));
    for r in rows {
        let route = match r.route {
            Route::Straight => "straight".to_string(),
            Route::Curved(rad) => format!("curved (R = {rad} m)"),
        };
        let p: Vec<String> = r.percent.iter().map(|v| format!("{v:.1}")).collect();
        s.push_str(&format!("| {route} | {} | {} |\n", r.method, p.join(" / ")));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::{position_error, preset, rotation_error_deg};

    #[test]
    fn fusion_rules() {
        let q = Quat::from_axis_and_angle([0.0, 0.0, 1.0], 0.3).unwrap();
        let l = Pose::from_rotation_and_center(q, [0.0, 0.0, 1.5]);
        let r = Pose::from_rotation_and_center(q, [0.0, -0.5, 1.5]);
        let rig = r.compose(&l.inverse());
        // right only: moved into the left camera exactly
        let f = fuse_rig(None, Some(&r), &rig).unwrap();
        assert!(position_error(&f, &l) < 1e-12 && rotation_error_deg(&f, &l) < 1e-6);
        // both, with the left shifted 0.2 m: centre is the mean
        let l2 = Pose::from_rotation_and_center(q, [0.2, 0.0, 1.5]);
        let f = fuse_rig(Some(&l2), Some(&r), &rig).unwrap();
        assert!((f.camera_center()[0] - 0.1).abs() < 1e-12);
        assert!(fuse_rig(None, None, &rig).is_none());
        let seq = fill_sequence(&[Some(l), None, Some(l2), None]);
        assert!((seq[1].unwrap().camera_center()[0] - 0.1).abs() < 1e-12);
        assert!(seq[3].is_none());
    }

    #[test]
    fn simulation_shape() {
        let th = preset("aachen_v1_1").unwrap();
        let cfg = RigSimConfig::default();
        for route in [Route::Straight, Route::Curved(20.0)] {
            let rows = simulate(route, &cfg, &th).unwrap();
            let (cur, rig, seq) = (&rows[0].percent, &rows[1].percent, &rows[2].percent);
            // current: bounded by the 70 % success rate
            assert!((cur[2] - 70.0).abs() < 3.0, "{cur:?}");
            for k in 0..3 {
                assert!(rig[k] > cur[k] && seq[k] >= rig[k], "{rows:?}");
            }
            // both cameras fail 9 % of the time
            assert!((rig[2] - 91.0).abs() < 3.0, "{rig:?}");
        }
    }
}

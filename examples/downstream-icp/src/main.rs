//! A downstream project that registers two point clouds with skyloc-icp,
//! its only dependency: the target is a synthetic scene, the source the same
//! scene moved by a known rigid transform; GICP recovers the transform.
//!
//! `cargo run -p downstream-icp` prints the recovered transform and its
//! error against the truth.

use skyloc_icp::synthetic::{scene, transform_error, transform_points};
use skyloc_icp::{IcpParams, IcpResult, Method, Quat, Sim3, Target, register};

/// Points in the synthetic scene.
const POINTS: usize = 20_000;
/// Noise of each cloud (metres).
const NOISE: f64 = 0.005;
/// Seeds of the two clouds' noise.
const SEEDS: [u64; 2] = [1, 2];
/// Rotation of the true motion (axis times angle, radians) and translation
/// (metres): small enough for ICP from the identity.
const ROTATION: [f64; 3] = [0.0, 0.0, 0.05];
const TRANSLATION: [f64; 3] = [0.3, -0.2, 0.1];

/// Register a moved copy of the scene back onto it; returns the truth (source
/// to target) and the result.
fn run() -> skyloc_icp::Result<(Sim3, IcpResult)> {
    let target_points = scene(POINTS, NOISE, SEEDS[0]);
    let motion = Sim3::new(1.0, Quat::from_axis_angle(ROTATION)?, TRANSLATION)?;
    // The source is the scene seen from the moved frame: x_src = motion(x_tgt),
    // so source-to-target is motion's inverse.
    let source_points = transform_points(&scene(POINTS, NOISE, SEEDS[1]), &motion);
    let params = IcpParams::new(Method::Gicp);
    let target = Target::new(&target_points, &params.target_options())?;
    let result = register(&source_points, &target, &params, None)?;
    Ok((motion.inverse(), result))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let (truth, result) = run()?;
    let (rot_deg, trans, _) = transform_error(&truth, &result.transform);
    println!(
        "GICP: {} iterations, fitness {:.3}, RMSE {:.4} m, stopped by {:?}",
        result.iterations, result.fitness, result.inlier_rmse, result.stop_reason
    );
    for row in result.matrix {
        println!(
            "  [{:9.5} {:9.5} {:9.5} {:9.5}]",
            row[0], row[1], row[2], row[3]
        );
    }
    println!("error against the truth: {rot_deg:.4} deg, {trans:.4} m");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rotation and translation error the registration must stay within.
    const MAX_ROTATION_DEG: f64 = 0.05;
    const MAX_TRANSLATION: f64 = 0.01;

    #[test]
    fn recovers_the_known_motion() -> Result<(), Box<dyn std::error::Error>> {
        let (truth, result) = run()?;
        let (rot_deg, trans, _) = transform_error(&truth, &result.transform);
        assert!(result.converged, "{:?}", result.stop_reason);
        assert!(rot_deg < MAX_ROTATION_DEG, "{rot_deg} deg");
        assert!(trans < MAX_TRANSLATION, "{trans} m");
        Ok(())
    }
}

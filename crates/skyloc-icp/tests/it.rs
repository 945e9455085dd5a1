//! Real-data registration tests (skipped with a message when
//! `../shared/data` is absent).
//!
//! * `bun0 -> bun4` (Stanford bunny scans, PCL copies): two scans ~45 deg
//!   apart about the vertical; registered with the global step and GICP,
//!   checked by fitness / RMSE (no ground truth in the files).
//! * Autzen `thin-1 -> thin-2` (halves of one LiDAR tile, same frame): the
//!   true transform is the identity (see the test for why it only checks a
//!   bounded drift).

use skyloc_core::pose::Sim3;
use skyloc_core::testing::shared_data;
use skyloc_icp::{IcpParams, Method, Target, global, register, synthetic};
use skyloc_io::pointcloud::read;

/// Displacement (units of the cloud) of `p` under `t`.
fn displacement(t: &Sim3, p: [f64; 3]) -> f64 {
    let q = t.transform_point(p);
    ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) + (q[2] - p[2]).powi(2)).sqrt()
}

/// The thin halves (5.3 k points each, US survey feet) barely overlap: at the
/// identity only 5 % of thin-1 lies within 30 ft of thin-2 (median nearest
/// distance 670 ft). Measured (via .npy copies, examples/register_npy.rs):
/// max correspondence 30 ft -> 1.5 deg off identity for every method; with
/// 100 ft point-to-point drifts 8.15 deg, exactly as Open3D's
/// point-to-point on the same pair (fitness 0.403, RMSE 40.47 in both).
/// So this pair checks robustness (no panic, bounded drift at small
/// distances), not accuracy.
#[test]
fn autzen_halves_stay_near_identity() {
    let (Some(a), Some(b)) = (
        shared_data("autzen/thin-1.las"),
        shared_data("autzen/thin-2.las"),
    ) else {
        return;
    };
    let src = read(&a).unwrap();
    let tgt = read(&b).unwrap();
    let c = src.positions.iter().fold([0.0; 3], |acc, p| {
        [acc[0] + p[0], acc[1] + p[1], acc[2] + p[2]]
    });
    let n = src.positions.len() as f64;
    let centroid = [c[0] / n, c[1] / n, c[2] / n];
    for m in [Method::PointToPoint, Method::PointToPlane, Method::Gicp] {
        let mut p = IcpParams::new(m);
        p.max_correspondence_distance = 30.0;
        p.drop_exact_zero = true;
        let t = Target::new(&tgt.positions, &p.target_options()).unwrap();
        let r = register(&src.positions, &t, &p, None).unwrap();
        let (dr, _, _) = synthetic::transform_error(&Sim3::identity(), &r.transform);
        let moved = displacement(&r.transform, centroid);
        eprintln!(
            "autzen {m:?}: {dr:.4} deg, centroid moved {moved:.1} ft, fitness {:.3}, {:?}",
            r.fitness, r.stop_reason
        );
        assert!(dr < 2.0, "{m:?}: {dr} deg");
        assert!(moved < 100.0, "{m:?}: {moved} ft");
    }
}

#[test]
fn bunny_scans_register() {
    let (Some(a), Some(b)) = (shared_data("pcl/bun0.pcd"), shared_data("pcl/bun4.pcd")) else {
        return;
    };
    let src = read(&a).unwrap();
    let tgt = read(&b).unwrap();
    let g = global::GlobalParams::from_voxel(0.005);
    let mut p = IcpParams::new(Method::Gicp);
    p.max_correspondence_distance = 0.01;
    let (gr, r) = global::register_global(&src.positions, &tgt.positions, &g, &p).unwrap();
    eprintln!(
        "bunny: global inliers {}/{}, icp fitness {:.3} rmse {:.5} iters {} {:?}",
        gr.inliers, gr.matches, r.fitness, r.inlier_rmse, r.iterations, r.stop_reason
    );
    // Measured via .npy copies: fitness 0.91, RMSE 3.8 mm for every
    // method (global: 25 of 97 FPFH matches agree).
    assert!(r.converged);
    assert!(r.fitness > 0.8, "fitness {}", r.fitness);
    assert!(r.inlier_rmse < 0.005, "rmse {}", r.inlier_rmse);
    // ICP from the identity alone (the scans are far apart) does worse.
    let t = Target::new(&tgt.positions, &p.target_options()).unwrap();
    let r0 = register(&src.positions, &t, &p, None).unwrap();
    eprintln!("bunny from identity: fitness {:.3}", r0.fitness);
}

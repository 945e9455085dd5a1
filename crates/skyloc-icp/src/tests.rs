//! Registration tests on synthetic scenes.

use crate::synthetic::{scene, transform_error, transform_points};
use crate::*;
use skyloc_core::pose::{Quat, Sim3};

const N: usize = 3000;

fn sim(scale: f64, axis: [f64; 3], deg: f64, t: [f64; 3]) -> Sim3 {
    Sim3::new(
        scale,
        Quat::from_axis_and_angle(axis, deg.to_radians()).unwrap(),
        t,
    )
    .unwrap()
}

fn truth_rigid() -> Sim3 {
    sim(1.0, [0.3, -0.5, 0.8], 10.0, [0.5, -0.3, 0.2])
}

/// Target scene, and source = truth⁻¹ applied to `src_pts`.
fn pair(src_pts: &[[f64; 3]], truth: &Sim3) -> Vec<[f64; 3]> {
    transform_points(src_pts, &truth.inverse())
}

fn params(method: Method, with_scale: bool) -> IcpParams {
    let mut p = IcpParams::new(method);
    p.with_scale = with_scale;
    p.max_correspondence_distance = 2.0;
    p.max_iterations = 200;
    p
}

fn run(src: &[[f64; 3]], tgt: &[[f64; 3]], p: &IcpParams) -> IcpResult {
    let t = Target::new(tgt, &p.target_options()).unwrap();
    register(src, &t, p, None).unwrap()
}

fn check(r: &IcpResult, truth: &Sim3, max_deg: f64, max_t: f64, label: &str) {
    let (dr, dt, ds) = transform_error(truth, &r.transform);
    eprintln!(
        "{label}: rot {dr:.2e} deg, trans {dt:.2e}, scale {ds:.2e}, iters {}, stop {:?}, fit {:.3}, rmse {:.2e}",
        r.iterations, r.stop_reason, r.fitness, r.inlier_rmse
    );
    assert!(r.converged, "{label}: not converged ({:?})", r.stop_reason);
    assert!(dr < max_deg, "{label}: rotation error {dr} deg");
    assert!(dt < max_t, "{label}: translation error {dt}");
    assert!(ds < max_t, "{label}: scale error {ds}");
}

#[test]
fn noise_free_rigid_all_methods() {
    let tgt = scene(N, 0.0, 1);
    let truth = truth_rigid();
    let src = pair(&tgt, &truth);
    for m in [Method::PointToPoint, Method::PointToPlane, Method::Gicp] {
        let r = run(&src, &tgt, &params(m, false));
        check(&r, &truth, 0.01, 1e-3, &format!("{m:?} rigid"));
        assert_eq!(r.scale, 1.0);
    }
}

#[test]
fn noise_free_sim3_all_methods() {
    let tgt = scene(N, 0.0, 1);
    let truth = sim(1.15, [0.1, 0.2, 1.0], 8.0, [0.3, 0.2, -0.1]);
    let src = pair(&tgt, &truth);
    for m in [Method::PointToPoint, Method::PointToPlane, Method::Gicp] {
        let r = run(&src, &tgt, &params(m, true));
        check(&r, &truth, 0.01, 1e-3, &format!("{m:?} sim3"));
    }
}

/// Independent samplings, 1 cm noise (1 % of a metre; the room is 10 m).
#[test]
fn noisy_independent_samplings() {
    let tgt = scene(N, 0.01, 1);
    let truth = truth_rigid();
    let src = pair(&scene(N, 0.01, 2), &truth);
    for (m, deg, tr) in [
        (Method::PointToPoint, 0.5, 0.05),
        (Method::PointToPlane, 0.1, 0.01),
        (Method::Gicp, 0.1, 0.01),
    ] {
        let r = run(&src, &tgt, &params(m, false));
        check(&r, &truth, deg, tr, &format!("{m:?} noisy"));
    }
    let truth_s = sim(0.9, [0.0, 0.3, 1.0], 6.0, [0.2, 0.1, 0.0]);
    let src = pair(&scene(N, 0.01, 2), &truth_s);
    for (m, deg, tr) in [(Method::PointToPlane, 0.1, 0.01), (Method::Gicp, 0.1, 0.01)] {
        let r = run(&src, &tgt, &params(m, true));
        check(&r, &truth_s, deg, tr, &format!("{m:?} noisy sim3"));
    }
}

/// Source (x < 8 m) and target (x > 5.5 m) overlap in a strip with a box
/// and the cylinder: about 30 % of the source.
#[test]
fn partial_overlap_30_percent() {
    let truth = sim(1.0, [0.0, 0.0, 1.0], 4.0, [0.2, -0.1, 0.05]);
    let tgt: Vec<[f64; 3]> = scene(2 * N, 0.01, 1)
        .into_iter()
        .filter(|p| p[0] > 5.5)
        .collect();
    let src_w: Vec<[f64; 3]> = scene(2 * N, 0.01, 2)
        .into_iter()
        .filter(|p| p[0] < 8.0)
        .collect();
    let overlap = src_w.iter().filter(|p| p[0] > 5.5).count() as f64 / src_w.len() as f64;
    assert!((0.2..0.4).contains(&overlap), "overlap {overlap}");
    let src = pair(&src_w, &truth);
    // The overlap's boundary biases every method slightly (measured:
    // 0.1-0.2 deg, 1.5-3 cm); tolerances 0.3 deg / 4 cm.
    for (m, kernel) in [
        (Method::PointToPlane, RobustKernel::Tukey(0.2)),
        (Method::Gicp, RobustKernel::Huber(0.05)),
        (Method::PointToPoint, RobustKernel::Tukey(0.2)),
    ] {
        let mut p = params(m, false);
        p.max_correspondence_distance = 0.5;
        p.kernel = kernel;
        let r = run(&src, &tgt, &p);
        check(&r, &truth, 0.3, 0.04, &format!("{m:?} overlap"));
        assert!(r.fitness < 0.6, "fitness {}", r.fitness);
    }
}

#[test]
fn robust_kernels_with_outliers() {
    let tgt = scene(N, 0.005, 1);
    let truth = truth_rigid();
    let mut src_w = scene(N, 0.005, 2);
    let mut rng = rng::SplitMix64::new(9);
    for _ in 0..N / 5 {
        src_w.push([
            rng.uniform() * 10.0,
            rng.uniform() * 8.0,
            rng.uniform() * 3.0,
        ]);
    }
    let src = pair(&src_w, &truth);
    for k in [
        RobustKernel::Huber(0.05),
        RobustKernel::Cauchy(0.05),
        RobustKernel::Tukey(0.2),
    ] {
        let mut p = params(Method::Gicp, false);
        p.kernel = k;
        p.max_correspondence_distance = 1.0;
        let r = run(&src, &tgt, &p);
        check(&r, &truth, 0.1, 0.01, &format!("{k:?}"));
    }
}

#[test]
fn deterministic_across_thread_counts() {
    let tgt = scene(N, 0.01, 1);
    let truth = truth_rigid();
    let src = pair(&scene(N, 0.01, 2), &truth);
    for m in [Method::PointToPoint, Method::PointToPlane, Method::Gicp] {
        let p = IcpParams {
            trace: true,
            ..params(m, true)
        };
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let two = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let a = one.install(|| run(&src, &tgt, &p));
        let b = two.install(|| run(&src, &tgt, &p));
        assert_eq!(a, b, "{m:?}");
        assert_eq!(a.trace.len(), a.iterations);
    }
}

#[test]
fn target_reused_across_calls() {
    let tgt = scene(N, 0.0, 1);
    let p = params(Method::Gicp, false);
    let t = Target::new(&tgt, &p.target_options()).unwrap();
    for (i, deg) in [3.0, 7.0].into_iter().enumerate() {
        let truth = sim(1.0, [1.0, 0.0, 1.0], deg, [0.1 * i as f64, 0.0, 0.0]);
        let src = pair(&tgt, &truth);
        let r = register(&src, &t, &p, None).unwrap();
        check(&r, &truth, 0.01, 1e-3, "reuse");
    }
    // Initial guess = truth: converges at once.
    let truth = truth_rigid();
    let src = pair(&tgt, &truth);
    let r = register(&src, &t, &p, Some(&truth)).unwrap();
    assert!(r.iterations <= 3, "{}", r.iterations);
}

#[test]
fn utm_sized_coordinates() {
    let off = [500_000.0, 5_000_000.0, 100.0];
    let tgt: Vec<[f64; 3]> = scene(N, 0.0, 1)
        .into_iter()
        .map(|p| [p[0] + off[0], p[1] + off[1], p[2] + off[2]])
        .collect();
    let truth = Sim3::new(
        1.0,
        Quat::from_axis_and_angle([0.0, 0.0, 1.0], 0.5f64.to_radians()).unwrap(),
        [0.0; 3],
    )
    .unwrap();
    // A rotation about a point near the data, expressed in UTM frame.
    let c = Sim3::new(1.0, Quat::IDENTITY, [off[0] + 5.0, off[1] + 4.0, off[2]]).unwrap();
    let truth = c.compose(&truth).compose(&c.inverse());
    let src = pair(&tgt, &truth);
    let r = run(&src, &tgt, &params(Method::PointToPlane, false));
    check(&r, &truth, 0.01, 1e-3, "utm");
}

#[test]
fn bad_input_errors() {
    let p = params(Method::Gicp, false);
    let good = scene(100, 0.0, 1);
    assert!(matches!(
        Target::new(&[], &p.target_options()),
        Err(Error::TooFewPoints { count: 0, .. })
    ));
    assert!(Target::new(&[[0.0; 3], [1.0, 0.0, 0.0]], &p.target_options()).is_err());
    let nan = vec![[f64::NAN, 0.0, 0.0]; 10];
    assert!(Target::new(&nan, &p.target_options()).is_err());
    let t = Target::new(&good, &p.target_options()).unwrap();
    assert!(matches!(
        register(&[], &t, &p, None),
        Err(Error::TooFewPoints { what: "source", .. })
    ));
    assert!(register(&nan, &t, &p, None).is_err());
    for bad in [
        IcpParams {
            max_correspondence_distance: 0.0,
            ..p.clone()
        },
        IcpParams {
            max_correspondence_distance: f64::NAN,
            ..p.clone()
        },
        IcpParams {
            max_iterations: 0,
            ..p.clone()
        },
        IcpParams {
            kernel: RobustKernel::Huber(-1.0),
            ..p.clone()
        },
        IcpParams {
            relative_rmse: f64::NAN,
            ..p.clone()
        },
    ] {
        assert!(matches!(
            register(&good, &t, &bad, None),
            Err(Error::InvalidParameter(_))
        ));
    }
    // Method needs attributes the target lacks.
    let t_plain =
        Target::new(&good, &params(Method::PointToPoint, false).target_options()).unwrap();
    assert!(register(&good, &t_plain, &p, None).is_err());
    assert!(register(&good, &t_plain, &params(Method::PointToPlane, false), None).is_err());
}

#[test]
fn nan_and_zero_points_are_dropped() {
    let tgt = scene(N, 0.0, 1);
    let truth = truth_rigid();
    let mut src = pair(&tgt, &truth);
    src.extend([
        [f64::NAN, 1.0, 2.0],
        [0.0, f64::INFINITY, 0.0],
        [0.0; 3],
        [0.0; 3],
    ]);
    let mut tgt2 = tgt.clone();
    tgt2.extend([[f64::NAN; 3], [0.0; 3]]);
    let mut p = params(Method::Gicp, false);
    p.drop_exact_zero = true;
    let t = Target::new(&tgt2, &p.target_options()).unwrap();
    assert_eq!(t.dropped(), 2);
    let r = register(&src, &t, &p, None).unwrap();
    assert_eq!(r.source_points, N);
    check(&r, &truth, 0.01, 1e-3, "nan");
}

#[test]
fn no_correspondences_is_flagged() {
    let tgt = scene(500, 0.0, 1);
    let far = transform_points(&tgt, &sim(1.0, [0.0, 0.0, 1.0], 0.0, [100.0, 0.0, 0.0]));
    for m in [Method::PointToPoint, Method::PointToPlane, Method::Gicp] {
        let r = run(&far, &tgt, &params(m, false));
        assert_eq!(r.stop_reason, StopReason::TooFewCorrespondences);
        assert!(!r.converged);
        assert_eq!(r.correspondences, 0);
        assert_eq!(r.fitness, 0.0);
        assert_eq!(r.transform, Sim3::identity());
    }
}

#[test]
fn degenerate_geometry_is_flagged() {
    // Collinear points: point-to-point (with scale) cannot fix rotation.
    let line: Vec<[f64; 3]> = (0..100).map(|i| [i as f64 * 0.01, 0.0, 0.0]).collect();
    let shifted: Vec<[f64; 3]> = line.iter().map(|p| [p[0] + 0.003, p[1], p[2]]).collect();
    for ws in [false, true] {
        let r = run(&shifted, &line, &params(Method::PointToPoint, ws));
        assert_eq!(r.stop_reason, StopReason::Degenerate, "scale {ws}");
        assert!(!r.converged);
    }
    // A single plane: point-to-plane cannot fix the in-plane motion.
    let plane: Vec<[f64; 3]> = (0..400)
        .map(|i| [(i % 20) as f64 * 0.05, (i / 20) as f64 * 0.05, 0.0])
        .collect();
    let lifted: Vec<[f64; 3]> = plane.iter().map(|p| [p[0], p[1], p[2] + 0.01]).collect();
    let r = run(&lifted, &plane, &params(Method::PointToPlane, false));
    assert_eq!(r.stop_reason, StopReason::Degenerate);
    assert!(!r.converged);
    // All points equal.
    let same = vec![[1.0, 2.0, 3.0]; 50];
    for m in [Method::PointToPoint, Method::PointToPlane, Method::Gicp] {
        let r = run(&same, &same, &params(m, true));
        assert!(!r.converged, "{m:?}: {:?}", r.stop_reason);
    }
    // Exactly 3 points, point-to-point rigid: fine.
    let tri = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
    let r = run(&tri, &tri, &params(Method::PointToPoint, false));
    assert!(r.converged);
}

#[test]
fn max_iterations_is_reported() {
    let tgt = scene(N, 0.01, 1);
    let truth = truth_rigid();
    let src = pair(&scene(N, 0.01, 2), &truth);
    let mut p = params(Method::PointToPoint, false);
    p.max_iterations = 2;
    let r = run(&src, &tgt, &p);
    assert_eq!(r.stop_reason, StopReason::MaxIterations);
    assert_eq!(r.iterations, 2);
    assert!(!r.converged);
}

#[test]
fn multiscale_recovers_larger_error() {
    let tgt = scene(4 * N, 0.005, 1);
    let truth = sim(1.0, [0.2, 0.1, 1.0], 20.0, [1.0, -0.6, 0.3]);
    let src = pair(&scene(4 * N, 0.005, 2), &truth);
    let levels = [
        PyramidLevel::from_voxel(0.5, 4.0, 50),
        PyramidLevel::from_voxel(0.2, 3.0, 50),
        PyramidLevel::from_voxel(0.05, 3.0, 50),
    ];
    let r = register_multiscale(&src, &tgt, &params(Method::Gicp, false), &levels, None).unwrap();
    assert_eq!(r.levels.len(), 3);
    check(&r.result, &truth, 0.1, 0.01, "multiscale");
    assert!(register_multiscale(&src, &tgt, &params(Method::Gicp, false), &[], None).is_err());
}

#[test]
fn global_registration_then_icp() {
    let tgt = scene(6 * N, 0.005, 1);
    let truth = sim(1.0, [0.0, 0.0, 1.0], 75.0, [2.0, -1.0, 0.5]);
    let src = pair(&scene(6 * N, 0.005, 2), &truth);
    let g = global::GlobalParams::from_voxel(0.15);
    let icp = IcpParams {
        max_correspondence_distance: 0.3,
        ..params(Method::Gicp, false)
    };
    let (gr, r) = global::register_global(&src, &tgt, &g, &icp).unwrap();
    let (dr, dt, _) = transform_error(&truth, &gr.transform);
    eprintln!(
        "global: {dr:.2} deg {dt:.3} m, inliers {}/{}",
        gr.inliers, gr.matches
    );
    assert!(dr < 5.0 && dt < 0.5, "global {dr} deg {dt} m");
    check(&r, &truth, 0.1, 0.01, "global+icp");
    // Deterministic on 1 and 2 threads.
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let a = one.install(|| global::global_registration(&src, &tgt, &g).unwrap());
    assert_eq!(a, gr);
}

#[test]
fn evaluate_matches_result() {
    let tgt = scene(N, 0.0, 1);
    let truth = truth_rigid();
    let src = pair(&tgt, &truth);
    let p = params(Method::PointToPoint, false);
    let t = Target::new(&tgt, &p.target_options()).unwrap();
    let (fit, rmse, n) = evaluate(&src, &t, &truth, 0.01).unwrap();
    assert_eq!(n, N);
    assert_eq!(fit, 1.0);
    assert!(rmse < 1e-9);
    let (fit0, _, _) = evaluate(&src, &t, &Sim3::identity(), 0.01).unwrap();
    assert!(fit0 < 0.2);
}

/// Sparse monocular-like maps: 1 000 points, independent samplings, 1 cm
/// noise, scale 1.15, 10 deg / 0.5 m: Sim(3) registration recovers it,
/// rigid registration cannot.
#[test]
fn sparse_sim3_needs_scale() {
    let tgt = scene(1000, 0.01, 1);
    let truth = sim(1.15, [0.3, -0.5, 0.8], 10.0, [0.3, -0.3, 0.3]);
    let src = pair(&scene(1000, 0.01, 2), &truth);
    // Measured: point 0.39 deg / 47 mm, plane 0.13 deg / 20 mm, GICP
    // 0.05 deg / 8 mm (scale error 9e-4, 5e-4, 2e-4).
    for (m, deg, tr) in [
        (Method::PointToPoint, 1.0, 0.1),
        (Method::PointToPlane, 0.3, 0.04),
        (Method::Gicp, 0.15, 0.02),
    ] {
        let r = run(&src, &tgt, &params(m, true));
        check(&r, &truth, deg, tr, &format!("{m:?} sparse sim3"));
        let rigid = run(&src, &tgt, &params(m, false));
        let (dr, dt, _) = transform_error(&truth, &rigid.transform);
        eprintln!("{m:?} sparse rigid: {dr:.3} deg {dt:.3}");
        assert!(dt > 0.1 || dr > 1.0, "rigid should not fit a 1.15 scale");
    }
}

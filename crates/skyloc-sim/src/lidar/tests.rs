use super::*;
use crate::render::test_scenes::{Block, TestScene};

/// A sensor at `c` with the LiDAR frame equal to the map frame.
fn level(c: [f64; 3]) -> Pose {
    Pose::from_rotation_and_center(Quat::IDENTITY, c)
}

fn downward() -> LidarParams {
    LidarParams {
        hfov_deg: 360.0,
        v_min_deg: -80.0,
        v_max_deg: -20.0,
        h_res_deg: 3.0,
        v_res_deg: 10.0,
        max_range: 80.0,
        max_window_pixels: 1 << 18,
        ..LidarParams::default()
    }
}

#[test]
fn ranges_to_a_flat_plane_match_within_noise() {
    let scene = TestScene::plane(200.0, 10.0, 0.0, 0.0);
    let c = [100.0, 100.0, 30.0];
    let params = downward();
    let cloud = lidar_scan(&scene, &level(c), &params).unwrap();
    cloud.validate().unwrap();
    let (n_h, n_v) = params.pattern();
    assert_eq!((n_h, n_v), (120, 7));
    assert_eq!(cloud.len(), n_h * n_v, "every beam hits the plane");
    let sigma = params.range_noise.sigma_m;
    let mut sum2 = 0.0;
    for (i, p) in cloud.positions.iter().enumerate() {
        let d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
        let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        // Beam elevation from its index (azimuth-major order).
        let e = (params.v_min_deg + (i % n_v) as f64 * params.v_res_deg).to_radians();
        let expected = 20.0 / (-e.sin());
        let res = r - expected;
        assert!(res.abs() < 5.0 * sigma, "beam {i}: {r} vs {expected}");
        // Direction preserved.
        assert!((d[2] / r - e.sin()).abs() < 1e-9);
        sum2 += res * res;
    }
    let std = (sum2 / cloud.len() as f64).sqrt();
    assert!((std - sigma).abs() < 0.15 * sigma, "std {std}");
    // Intensity: luma of the texture times cos(incidence) = |sin e|.
    let intensity = cloud.intensity.as_ref().unwrap();
    for (i, p) in cloud.positions.iter().enumerate().step_by(37) {
        let e = (params.v_min_deg + (i % n_v) as f64 * params.v_res_deg).to_radians();
        // Exact hit point (the noise only moves the point along the beam).
        let d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
        let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let s = 20.0 / (-e.sin()) / r;
        let hit = [c[0] + s * d[0], c[1] + s * d[1]];
        let col = scene.color(hit[0], hit[1]);
        let luma = (0.2126 * col[0] + 0.7152 * col[1] + 0.0722 * col[2]) / 255.0;
        let expected = 65535.0 * luma * (-e.sin());
        // The window is sampled at ~0.3 m: allow a few % of texture change.
        assert!(
            (f64::from(intensity[i]) - expected).abs() < 0.05 * 65535.0,
            "beam {i}: {} vs {expected}",
            intensity[i]
        );
    }
    assert!(
        cloud
            .classification
            .as_ref()
            .unwrap()
            .iter()
            .all(|&c| c == 3)
    );
}

#[test]
fn sensor_frame_and_mount() {
    let scene = TestScene::plane(200.0, 10.0, 0.0, 0.0);
    let c = [100.0, 100.0, 30.0];
    // Mount the LiDAR upside down (rotated 180° about x): its "upward"
    // beams now look down.
    let mount = Quat::from_axis_and_angle([1.0, 0.0, 0.0], std::f64::consts::PI).unwrap();
    let params = LidarParams {
        v_min_deg: 20.0,
        v_max_deg: 80.0,
        mount,
        range_noise: RangeNoise::default(),
        frame: LidarFrame::Sensor,
        ..downward()
    };
    let cloud = lidar_scan(&scene, &level(c), &params).unwrap();
    assert_eq!(cloud.len(), 120 * 7);
    for p in &cloud.positions {
        // In the (flipped) sensor frame the ground is at +20 m along z.
        assert!((p[2] - 20.0).abs() < 1e-6, "{p:?}");
    }
}

#[test]
fn dropout_fraction_and_determinism() {
    let scene = TestScene::plane(200.0, 10.0, 0.0, 0.0);
    let params = LidarParams {
        dropout: 0.3,
        h_res_deg: 1.0,
        seed: 11,
        ..downward()
    };
    let pose = level([100.0, 100.0, 30.0]);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| lidar_scan(&scene, &pose, &params).unwrap())
    };
    let a = run(1);
    let total = 360 * 7;
    let kept = a.len() as f64 / total as f64;
    assert!((kept - 0.7).abs() < 0.03, "kept {kept}");
    assert_eq!(a, run(2));
    assert_eq!(a, run(2));
    let other = lidar_scan(
        &scene,
        &pose,
        &LidarParams {
            seed: 12,
            ..params.clone()
        },
    )
    .unwrap();
    assert_ne!(a, other);
}

#[test]
fn a_box_blocks_beams() {
    let scene = TestScene::plane(200.0, 0.0, 0.0, 0.0).with_block(Block {
        min: [110.0, 90.0],
        max: [120.0, 110.0],
        top: 40.0,
    });
    // Horizontal beams towards +x at 10 m height hit the wall at x = 110.
    let params = LidarParams {
        hfov_deg: 10.0,
        h_res_deg: 1.0,
        v_min_deg: 0.0,
        v_max_deg: 0.0,
        range_noise: RangeNoise::default(),
        gsd: Some(0.1),
        max_range: 30.0,
        max_window_pixels: 1 << 20,
        ..downward()
    };
    let cloud = lidar_scan(&scene, &level([100.0, 100.0, 10.0]), &params).unwrap();
    assert_eq!(cloud.len(), 11);
    for p in &cloud.positions {
        // The wall is a ramp between the cell centres around x = 110.
        assert!((p[0] - 110.0).abs() <= 0.1, "{p:?}");
        assert!((p[2] - 10.0).abs() < 1e-9);
    }
    assert!(
        cloud
            .classification
            .as_ref()
            .unwrap()
            .iter()
            .all(|&c| c == 6 || c == 3)
    );
}

#[test]
fn bad_sensors_are_errors() {
    let scene = TestScene::plane(200.0, 10.0, 0.0, 0.0);
    let p = downward();
    assert!(matches!(
        lidar_scan(&scene, &level([100.0, 100.0, 5.0]), &p),
        Err(Error::Frame { .. })
    ));
    assert!(matches!(
        lidar_scan(&scene, &level([-5.0, 100.0, 50.0]), &p),
        Err(Error::Frame { .. })
    ));
    for bad in [
        LidarParams {
            dropout: 1.5,
            ..p.clone()
        },
        LidarParams {
            h_res_deg: 0.0,
            ..p.clone()
        },
        LidarParams {
            v_min_deg: 10.0,
            v_max_deg: -10.0,
            ..p.clone()
        },
        LidarParams {
            max_range: -1.0,
            ..p.clone()
        },
    ] {
        assert!(matches!(
            lidar_scan(&scene, &level([100.0, 100.0, 30.0]), &bad),
            Err(Error::InvalidParams(_))
        ));
    }
}

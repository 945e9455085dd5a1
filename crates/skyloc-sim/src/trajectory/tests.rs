use super::*;
use crate::scene::{SceneInfo, SceneWindow};
use skyloc_core::camera::footprint_on_plane;
use skyloc_core::polygon::convex_intersection;

/// Flat ground at `z0` over `[0, size]²`, with an optional hole (unknown
/// height) in `[hole.0, hole.1]²`.
#[derive(Debug)]
struct Flat {
    info: SceneInfo,
    z0: f64,
    hole: Option<(f64, f64)>,
}

impl Flat {
    fn new(size: f64, z0: f64) -> Self {
        Self {
            info: SceneInfo {
                name: "flat".into(),
                min: [0.0, 0.0],
                max: [size, size],
                gsd: 1.0,
                height_range: (z0, z0),
                crs: None,
                has_labels: false,
            },
            z0,
            hole: None,
        }
    }
}

impl Scene for Flat {
    fn info(&self) -> &SceneInfo {
        &self.info
    }
    fn window(&self, min: [f64; 2], max: [f64; 2], gsd: f64) -> Result<SceneWindow> {
        let (origin, width, height) = SceneWindow::grid(min, max, gsd, 1 << 20)?;
        Ok(SceneWindow {
            origin,
            gsd,
            width,
            height,
            rgb: vec![[0; 3]; width * height],
            elevation: vec![self.z0 as f32; width * height],
            labels: None,
        })
    }
    fn height_at(&self, x: f64, y: f64) -> Option<f64> {
        if let Some((a, b)) = self.hole
            && x >= a
            && x <= b
            && y >= a
            && y <= b
        {
            return None;
        }
        self.info.contains(x, y).then_some(self.z0)
    }
}

fn k() -> Intrinsics {
    Intrinsics::new(640, 480, 500.0, 500.0, 320.0, 240.0).unwrap()
}

fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
    a.iter().zip(&b).all(|(x, y)| (x - y).abs() < tol)
}

/// Image "up" (camera -y) in world coordinates.
fn image_up(p: &Pose) -> [f64; 3] {
    p.rotation.conjugate().rotate([0.0, -1.0, 0.0])
}

#[test]
fn attitude_convention() {
    let c = [10.0, 20.0, 100.0];
    let p = camera_pose(c, 0.0, 0.0, 0.0).unwrap();
    assert!(close(p.viewing_direction(), [0.0, 0.0, -1.0], 1e-12));
    assert!(close(image_up(&p), [0.0, 1.0, 0.0], 1e-12));
    assert!(close(p.camera_center(), c, 1e-9));
    // Image right (camera +x) points east for heading 0.
    assert!(close(
        p.rotation.conjugate().rotate([1.0, 0.0, 0.0]),
        [1.0, 0.0, 0.0],
        1e-12
    ));
    // Heading 90: image up is east, right is south.
    let p = camera_pose(c, 90.0, 0.0, 0.0).unwrap();
    assert!(close(image_up(&p), [1.0, 0.0, 0.0], 1e-12));
    assert!(close(
        p.rotation.conjugate().rotate([1.0, 0.0, 0.0]),
        [0.0, -1.0, 0.0],
        1e-12
    ));
    // A point 10 m east of the nadir point appears above the image centre.
    let q = p.transform_point([20.0, 20.0, 0.0]);
    assert!(q[1] < 0.0 && q[0].abs() < 1e-9);
    // Pitch 30 towards heading 90: the axis points east and down.
    let p = camera_pose(c, 90.0, 30.0, 0.0).unwrap();
    let s = 30f64.to_radians();
    assert!(close(
        p.viewing_direction(),
        [s.sin(), 0.0, -s.cos()],
        1e-12
    ));
    // Roll rotates about the optical axis, keeping it.
    let r = camera_pose(c, 90.0, 30.0, 10.0).unwrap();
    assert!(close(r.viewing_direction(), p.viewing_direction(), 1e-12));
    assert!((r.rotation.angle_to(&p.rotation) - 10f64.to_radians()).abs() < 1e-9);
    assert!(camera_rotation(f64::NAN, 0.0, 0.0).is_err());
}

#[test]
fn lawn_mower_overlaps_and_nadir() {
    let scene = Flat::new(1000.0, 50.0);
    let params = LawnMowerParams {
        area: Some([[200.0, 200.0], [700.0, 800.0]]),
        altitude: AltitudeMode::Agl(100.0),
        side_overlap: 0.6,
        front_overlap: 0.75,
        line_heading_deg: 0.0,
        speed_m_s: 5.0,
        max_frames: 10_000,
    };
    let t = lawn_mower(&scene, &k(), &params).unwrap();
    assert!(t.skipped.is_empty());
    // Footprint 128 m across (x) by 96 m along (y); spacing 51.2 m / 24 m.
    let fp: Vec<_> = t
        .frames
        .iter()
        .map(|f| footprint_on_plane(&f.pose, &k(), 50.0).unwrap())
        .collect();
    let area = fp[0].area();
    assert!((area - 128.0 * 96.0).abs() < 1e-6);
    let lines: Vec<f64> = {
        let mut xs: Vec<f64> = t.frames.iter().map(|f| f.pose.camera_center()[0]).collect();
        xs.dedup_by(|a, b| (*a - *b).abs() < 1e-6);
        xs
    };
    let per_line = t.frames.len() / lines.len();
    assert_eq!(per_line * lines.len(), t.frames.len());
    // Coverage: lines span the rectangle.
    assert!(lines[0] - 64.0 <= 200.0 && lines.last().unwrap() + 64.0 >= 700.0);
    for f in &t.frames {
        assert!(close(f.pose.viewing_direction(), [0.0, 0.0, -1.0], 1e-12));
        assert!((f.altitude_agl - 100.0).abs() < 1e-9);
        assert!((f.pose.camera_center()[2] - 150.0).abs() < 1e-9);
    }
    // Front overlap between consecutive frames of line 0.
    let front = convex_intersection(&fp[0], &fp[1]).area() / area;
    assert!((front - 0.75).abs() < 1e-9, "{front}");
    // Side overlap: frame i of line 0 and the frame of line 1 at the same y.
    let y0 = t.frames[0].pose.camera_center()[1];
    let j = (per_line..2 * per_line)
        .find(|&j| (t.frames[j].pose.camera_center()[1] - y0).abs() < 1e-6)
        .unwrap();
    let side = convex_intersection(&fp[0], &fp[j]).area() / area;
    assert!((side - 0.6).abs() < 1e-9, "{side}");
    // Line 0 flies north (image up = north), line 1 south.
    assert!(close(image_up(&t.frames[0].pose), [0.0, 1.0, 0.0], 1e-12));
    assert!(close(
        image_up(&t.frames[per_line].pose),
        [0.0, -1.0, 0.0],
        1e-12
    ));
    // Timestamps: 24 m at 5 m/s.
    assert!((t.frames[1].timestamp - t.frames[0].timestamp - 4.8).abs() < 1e-9);
    assert!(t.frames.windows(2).all(|w| w[1].timestamp > w[0].timestamp));
}

#[test]
fn lawn_mower_east_heading_and_msl() {
    let scene = Flat::new(600.0, 20.0);
    let params = LawnMowerParams {
        altitude: AltitudeMode::Msl(220.0),
        line_heading_deg: 90.0,
        ..Default::default()
    };
    let t = lawn_mower(&scene, &k(), &params).unwrap();
    let f0 = &t.frames[0];
    assert!(close(image_up(&f0.pose), [1.0, 0.0, 0.0], 1e-12));
    assert!((f0.altitude_agl - 200.0).abs() < 1e-9);
    // The first line is the left-most seen flying east: the northern one.
    let ys: Vec<f64> = t.frames.iter().map(|f| f.pose.camera_center()[1]).collect();
    assert!(ys.iter().all(|&y| y <= ys[0] + 1e-9));
    // Frames move east along the first line.
    assert!(t.frames[1].pose.camera_center()[0] > f0.pose.camera_center()[0]);
    assert!(
        lawn_mower(
            &scene,
            &k(),
            &LawnMowerParams {
                altitude: AltitudeMode::Msl(10.0),
                ..Default::default()
            }
        )
        .is_err()
    );
    assert!(
        lawn_mower(
            &scene,
            &k(),
            &LawnMowerParams {
                side_overlap: 1.0,
                ..Default::default()
            }
        )
        .is_err()
    );
}

#[test]
fn unknown_ground_frames_are_skipped() {
    let mut scene = Flat::new(1000.0, 0.0);
    scene.hole = Some((400.0, 600.0));
    let t = lawn_mower(&scene, &k(), &LawnMowerParams::default()).unwrap();
    assert!(!t.skipped.is_empty());
    assert!(t.skipped.iter().all(|(_, why)| why.contains("unknown")));
    let planned = t.frames.len() + t.skipped.len();
    let names: std::collections::BTreeSet<&str> = t
        .frames
        .iter()
        .map(|f| f.name.as_str())
        .chain(t.skipped.iter().map(|s| s.0.as_str()))
        .collect();
    assert_eq!(names.len(), planned);
}

#[test]
fn waypoint_timing_and_heading() {
    let scene = Flat::new(1000.0, 10.0);
    let params = WaypointParams {
        waypoints: vec![
            [100.0, 100.0, 50.0],
            [100.0, 200.0, 50.0],
            [200.0, 200.0, 100.0],
        ],
        z_is_agl: true,
        speed_m_s: 10.0,
        frame_interval_s: 2.5,
        gimbal_pitch_deg: 0.0,
        max_frames: 1000,
    };
    let t = waypoints(&scene, &params).unwrap();
    let len = 100.0 + 100.0f64.hypot(50.0);
    assert_eq!(t.frames.len(), (len / 25.0).floor() as usize + 1);
    for (i, f) in t.frames.iter().enumerate() {
        assert!((f.timestamp - 2.5 * i as f64).abs() < 1e-12);
    }
    // Frame 2 at 50 m along the first (northbound) leg.
    let f = &t.frames[2];
    assert!(close(f.pose.camera_center(), [100.0, 150.0, 60.0], 1e-9));
    assert!(close(image_up(&f.pose), [0.0, 1.0, 0.0], 1e-12));
    // Frame 5 at 125 m: 25 m along the second (eastbound, climbing) leg.
    let f = &t.frames[5];
    let s = 25.0 / 100.0f64.hypot(50.0);
    assert!(close(
        f.pose.camera_center(),
        [100.0 + 100.0 * s, 200.0, 60.0 + 50.0 * s],
        1e-9
    ));
    assert!(close(image_up(&f.pose), [1.0, 0.0, 0.0], 1e-12));
    assert!((f.altitude_agl - (50.0 + 50.0 * s)).abs() < 1e-9);
    // Gimbal pitch tilts forward.
    let t = waypoints(
        &scene,
        &WaypointParams {
            gimbal_pitch_deg: 45.0,
            ..params.clone()
        },
    )
    .unwrap();
    let d = t.frames[0].pose.viewing_direction();
    let h = 0.5f64.sqrt();
    assert!(close(d, [0.0, h, -h], 1e-12));
    // Exact end on the grid is included.
    let t = waypoints(
        &scene,
        &WaypointParams {
            waypoints: vec![[0.0, 0.0, 30.0], [0.0, 30.0, 30.0]],
            frame_interval_s: 1.0,
            ..params.clone()
        },
    )
    .unwrap();
    assert_eq!(t.frames.len(), 4);
    assert!(close(
        t.frames[3].pose.camera_center(),
        [0.0, 30.0, 40.0],
        1e-9
    ));
    assert!(
        waypoints(
            &scene,
            &WaypointParams {
                waypoints: vec![[0.0; 3]],
                ..params
            }
        )
        .is_err()
    );
}

#[test]
fn random_views_respect_ranges() {
    let scene = Flat::new(5000.0, 30.0);
    let p = RandomViewParams {
        n_frames: 2000,
        seed: 3,
        ..Default::default()
    };
    let t = random_views(&scene, &k(), &p).unwrap();
    assert_eq!(t.frames.len(), 2000);
    let mut pitches = Vec::new();
    for f in &t.frames {
        assert!((100.0..=600.0).contains(&f.altitude_agl));
        let d = f.pose.viewing_direction();
        let pitch = (-d[2]).acos().to_degrees();
        assert!(pitch <= 20.0 + 1e-9);
        pitches.push(pitch);
        // No roll: camera x stays horizontal.
        let x = f.pose.rotation.conjugate().rotate([1.0, 0.0, 0.0]);
        assert!(x[2].abs() < 1e-12);
        // The footprint stays inside the extent.
        let fp = footprint_on_plane(&f.pose, &k(), 30.0).unwrap();
        let (lo, hi) = fp.bounding_box().unwrap();
        assert!(lo[0] >= 0.0 && lo[1] >= 0.0 && hi[0] <= 5000.0 && hi[1] <= 5000.0);
    }
    // |N(0, 5)|: mean 5 sqrt(2/pi) = 3.99 (the clip at 4 sigma is negligible).
    let mean = pitches.iter().sum::<f64>() / pitches.len() as f64;
    assert!(
        (mean - 5.0 * (2.0 / std::f64::consts::PI).sqrt()).abs() < 0.2,
        "{mean}"
    );
    // Altitude uniform: mean 350.
    let alt = t.frames.iter().map(|f| f.altitude_agl).sum::<f64>() / 2000.0;
    assert!((alt - 350.0).abs() < 10.0);
    assert_eq!(t, random_views(&scene, &k(), &p).unwrap());
    assert_ne!(
        t,
        random_views(
            &scene,
            &k(),
            &RandomViewParams {
                seed: 4,
                ..p.clone()
            }
        )
        .unwrap()
    );
    // Clipping: a huge sigma piles up at the maximum.
    let t = random_views(
        &scene,
        &k(),
        &RandomViewParams {
            n_frames: 200,
            pitch_sigma_deg: 100.0,
            ..p.clone()
        },
    )
    .unwrap();
    let at_max = t
        .frames
        .iter()
        .filter(|f| ((-f.pose.viewing_direction()[2]).acos().to_degrees() - 20.0).abs() < 1e-6)
        .count();
    assert!(at_max > 150);
    let small = Flat::new(300.0, 0.0);
    assert!(random_views(&small, &k(), &p).is_err());
}

fn noise_frames(n: usize) -> Vec<TrajectoryFrame> {
    (0..n)
        .map(|i| {
            let c = [i as f64, 2.0 * i as f64, 100.0];
            TrajectoryFrame {
                name: frame_name(i),
                timestamp: i as f64,
                pose: camera_pose(c, (i * 37 % 360) as f64, (i % 7) as f64, 0.0).unwrap(),
                altitude_agl: 100.0,
            }
        })
        .collect()
}

fn std_of(v: &[f64]) -> f64 {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

#[test]
fn prior_noise_statistics() {
    let frames = noise_frames(20_000);
    // White position noise only.
    let noise = PriorNoise {
        bias_horizontal_sigma_m: 0.0,
        bias_vertical_sigma_m: 0.0,
        roll_sigma_deg: 0.0,
        pitch_sigma_deg: 0.0,
        yaw_sigma_deg: 0.0,
        ..Default::default()
    };
    let pri = prior_poses(&frames, &noise).unwrap();
    let err = |axis: usize, pri: &[Pose]| -> Vec<f64> {
        frames
            .iter()
            .zip(pri)
            .map(|(f, p)| p.camera_center()[axis] - f.pose.camera_center()[axis])
            .collect()
    };
    for (axis, s) in [(0, 2.0), (1, 2.0), (2, 4.0)] {
        let e = err(axis, &pri);
        assert!(
            (std_of(&e) / s - 1.0).abs() < 0.03,
            "axis {axis}: {}",
            std_of(&e)
        );
    }
    for (f, p) in frames.iter().zip(&pri) {
        assert!(f.pose.rotation.angle_to(&p.rotation) < 1e-12);
    }
    // Gauss-Markov bias only: stationary sigma and lag-1 correlation exp(-1/tau).
    let noise = PriorNoise {
        horizontal_sigma_m: 0.0,
        vertical_sigma_m: 0.0,
        bias_time_constant_s: 5.0,
        bias_horizontal_sigma_m: 1.0,
        bias_vertical_sigma_m: 2.0,
        ..noise
    };
    let pri = prior_poses(&frames, &noise).unwrap();
    let e = err(0, &pri);
    assert!((std_of(&e) - 1.0).abs() < 0.06, "{}", std_of(&e));
    let (num, den) = e
        .windows(2)
        .fold((0.0, 0.0), |(n, d), w| (n + w[0] * w[1], d + w[0] * w[0]));
    assert!((num / den - (-0.2f64).exp()).abs() < 0.02, "{}", num / den);
    assert!((std_of(&err(2, &pri)) - 2.0).abs() < 0.12);
    // Attitude: yaw only -> rotation angle sigma 2 deg, about world z.
    let yaw_only = PriorNoise {
        bias_horizontal_sigma_m: 0.0,
        bias_vertical_sigma_m: 0.0,
        roll_sigma_deg: 0.0,
        pitch_sigma_deg: 0.0,
        yaw_sigma_deg: 2.0,
        ..noise
    };
    let pri = prior_poses(&frames, &yaw_only).unwrap();
    let yaw: Vec<f64> = frames
        .iter()
        .zip(&pri)
        .map(|(f, p)| {
            // Axis of the world-frame error R' R^T must be z.
            let err = p.rotation.conjugate().multiply(&f.pose.rotation);
            let v = err.vector();
            assert!(v[0].abs() < 1e-9 && v[1].abs() < 1e-9);
            2.0 * v[2].atan2(err.w()).to_degrees()
        })
        .collect();
    assert!((std_of(&yaw) / 2.0 - 1.0).abs() < 0.03, "{}", std_of(&yaw));
    // All attitude terms: mean squared angle = 0.5² + 0.5² + 2².
    let att = PriorNoise {
        roll_sigma_deg: 0.5,
        pitch_sigma_deg: 0.5,
        ..yaw_only
    };
    let pri = prior_poses(&frames, &att).unwrap();
    let ms = frames
        .iter()
        .zip(&pri)
        .map(|(f, p)| f.pose.rotation.angle_to(&p.rotation).to_degrees().powi(2))
        .sum::<f64>()
        / frames.len() as f64;
    assert!((ms / 4.5 - 1.0).abs() < 0.05, "{ms}");
}

#[test]
fn zero_noise_is_truth_and_noise_is_deterministic() {
    let frames = noise_frames(50);
    let pri = prior_poses(&frames, &PriorNoise::none()).unwrap();
    for (f, p) in frames.iter().zip(&pri) {
        assert!(close(f.pose.camera_center(), p.camera_center(), 1e-9));
        assert!(f.pose.rotation.angle_to(&p.rotation) < 1e-12);
    }
    let n = PriorNoise::default();
    assert_eq!(
        prior_poses(&frames, &n).unwrap(),
        prior_poses(&frames, &n).unwrap()
    );
    assert_ne!(
        prior_poses(&frames, &n).unwrap(),
        prior_poses(&frames, &PriorNoise { seed: 1, ..n }).unwrap()
    );
    assert!(
        prior_poses(
            &frames,
            &PriorNoise {
                vertical_sigma_m: -1.0,
                ..n
            }
        )
        .is_err()
    );
    let json = serde_json::to_string(&n).unwrap();
    assert_eq!(serde_json::from_str::<PriorNoise>(&json).unwrap(), n);
    let lm = serde_json::to_string(&LawnMowerParams::default()).unwrap();
    assert!(
        lm.contains(r#""altitude":{"mode":"agl","metres":120.0}"#),
        "{lm}"
    );
}

#[test]
fn drift_grows_linearly_to_its_bound_and_keeps_attitude() {
    let frames = noise_frames(200);
    let truth: Vec<Pose> = frames.iter().map(|f| f.pose).collect();
    let times: Vec<f64> = frames.iter().map(|f| f.timestamp).collect();
    let drift = DriftParams {
        max_horizontal_m: 300.0,
        seed: 3,
        ..Default::default()
    };
    let out = drift_priors(&times, &truth, &drift).unwrap();
    let (t0, t1) = (times[0], times[times.len() - 1]);
    let mut dirs = Vec::new();
    for ((p, q), t) in truth.iter().zip(&out).zip(&times) {
        let (a, b) = (p.camera_center(), q.camera_center());
        let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let r = d[0].hypot(d[1]);
        assert!(
            (r - 300.0 * (t - t0) / (t1 - t0)).abs() < 1e-6,
            "{r} at {t}"
        );
        assert!(d[2].abs() < 1e-9);
        assert!(p.rotation.angle_to(&q.rotation) < 1e-12);
        if r > 1.0 {
            dirs.push(d[1].atan2(d[0]));
        }
    }
    // The direction wanders (a random walk of 10 deg per frame), never jumps.
    let turns: Vec<f64> = dirs
        .windows(2)
        .map(|w| {
            let mut a = w[1] - w[0];
            a -= std::f64::consts::TAU * (a / std::f64::consts::TAU).round();
            a.abs().to_degrees()
        })
        .collect();
    assert!(turns.iter().any(|&a| a > 1.0));
    assert!(turns.iter().all(|&a| a < 60.0), "{turns:?}");
    // Deterministic; another seed, another walk.
    assert_eq!(out, drift_priors(&times, &truth, &drift).unwrap());
    let other = drift_priors(&times, &truth, &DriftParams { seed: 4, ..drift }).unwrap();
    assert_ne!(out, other);
    // Zero drift is the identity; bad parameters are named.
    let same = drift_priors(&times, &truth, &DriftParams::default()).unwrap();
    for (p, q) in truth.iter().zip(&same) {
        assert!(
            p.camera_center()
                .iter()
                .zip(q.camera_center())
                .all(|(a, b)| (a - b).abs() < 1e-9)
        );
    }
    let bad = DriftParams {
        max_horizontal_m: -1.0,
        ..drift
    };
    assert!(
        drift_priors(&times, &truth, &bad)
            .unwrap_err()
            .to_string()
            .contains("max_horizontal_m")
    );
    assert!(drift_priors(&times[1..], &truth, &drift).is_err());
}

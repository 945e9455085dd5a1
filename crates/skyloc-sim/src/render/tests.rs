use super::test_scenes::{Block, TestScene, look, small_camera, tilted_north};
use super::*;

fn nadir(c: [f64; 3]) -> Pose {
    look(c, [0.0, 0.0, -1.0], [0.0, 1.0, 0.0])
}

fn psnr(a: &[u8], b: &[u8]) -> f64 {
    let mse = a
        .iter()
        .zip(b)
        .map(|(x, y)| (f64::from(*x) - f64::from(*y)).powi(2))
        .sum::<f64>()
        / a.len() as f64;
    10.0 * (255.0 * 255.0 / mse.max(1e-12)).log10()
}

/// Depth of the first hit of the pixel-centre ray on the analytic scene,
/// and whether it enters the block through its roof (`Some(true)`) or a
/// wall (`Some(false)`); `None` for the plane.
fn analytic_hit(
    scene: &TestScene,
    pose: &Pose,
    k: &Intrinsics,
    u: f64,
    v: f64,
    inflate: f64,
) -> (f64, Option<bool>) {
    let cam = Camera::new(pose, k);
    let d = cam.ray(u, v);
    let c = cam.c;
    let sg = (scene.z0 + scene.gx * c[0] + scene.gy * c[1] - c[2])
        / (d[2] - scene.gx * d[0] - scene.gy * d[1]);
    let mut best = (sg, None);
    if let Some(b) = scene.block {
        let lo = [b.min[0] - inflate, b.min[1] - inflate, -1e9];
        let hi = [b.max[0] + inflate, b.max[1] + inflate, b.top + inflate];
        let (mut t0, mut t1, mut axis) = (0.0_f64, f64::INFINITY, 3);
        for i in 0..3 {
            let (a, bb) = ((lo[i] - c[i]) / d[i], (hi[i] - c[i]) / d[i]);
            let (n, f) = (a.min(bb), a.max(bb));
            if n > t0 {
                t0 = n;
                axis = i;
            }
            t1 = t1.min(f);
        }
        if t0 <= t1 && t0 > 0.0 && t0 < sg {
            best = (t0, Some(axis == 2));
        }
    }
    best
}

#[test]
fn nadir_plane_reproduces_the_ortho() {
    let scene = TestScene::plane(200.0, 10.0, 0.0, 0.0);
    let k = small_camera();
    let pose = nadir([100.0, 100.0, 40.0]);
    let out = render(&scene, &pose, &k, &RenderParams::default()).unwrap();
    assert_eq!(out.coverage, 1.0);
    let cam = Camera::new(&pose, &k);
    let mut reference = Vec::new();
    for r in 0..k.height {
        for c in 0..k.width {
            let d = cam.ray(f64::from(c) + 0.5, f64::from(r) + 0.5);
            let s = (10.0 - cam.c[2]) / d[2];
            let p = cam.at(d, s);
            reference.extend(scene.color_u8(p[0], p[1]));
            let z = out.depth.get(c as usize, r as usize, 0).unwrap();
            assert!((f64::from(z) - 30.0).abs() < 1e-4, "depth {z}");
        }
    }
    let q = psnr(&out.rgb.data, &reference);
    assert!(q > 40.0, "PSNR {q:.1} dB");
    assert!(out.labels.data.iter().all(|&l| l == LandCover::Grass as u8));
}

#[test]
fn automatic_window_gsd_follows_the_image_gsd() {
    let scene = TestScene::plane(200.0, 10.0, 0.0, 0.0);
    let k = small_camera();
    let out = render(
        &scene,
        &nadir([100.0, 100.0, 30.0]),
        &k,
        &RenderParams::default(),
    )
    .unwrap();
    let expected = AUTO_GSD_FRACTION * 20.0 / k.fx;
    assert!(
        (out.window_gsd - expected).abs() < 1e-9,
        "{}",
        out.window_gsd
    );
    // High up, capped at 4 x native.
    let out = render(
        &scene,
        &nadir([100.0, 100.0, 150.0]),
        &k,
        &RenderParams::default(),
    )
    .unwrap();
    assert!((out.window_gsd - 0.4).abs() < 1e-12, "{}", out.window_gsd);
    // The window covers the footprint (~ 81 m wide at 140 m depth) with
    // margin, not much more.
    let width = out.window_max[0] - out.window_min[0];
    let footprint = 2.0 * 140.0 * (30.0_f64).to_radians().tan();
    assert!(
        width >= footprint && width < footprint + 2.0,
        "{width} vs {footprint}"
    );
}

fn assert_depth_on_surface(
    scene: &TestScene,
    pose: &Pose,
    k: &Intrinsics,
    margin_cells: f64,
) -> usize {
    let out = render(scene, pose, k, &RenderParams::default()).unwrap();
    assert_eq!(out.coverage, 1.0);
    let margin = margin_cells * out.window_gsd;
    let mut checked = 0;
    for p in depth_to_world(&out.depth, pose, k) {
        assert!(p[0].is_finite());
        if let Some(b) = scene.block {
            let near_edge = p[0] > b.min[0] - margin
                && p[0] < b.max[0] + margin
                && p[1] > b.min[1] - margin
                && p[1] < b.max[1] + margin
                && !(p[0] > b.min[0] + margin
                    && p[0] < b.max[0] - margin
                    && p[1] > b.min[1] + margin
                    && p[1] < b.max[1] - margin);
            if near_edge {
                continue;
            }
        }
        let err = (p[2] - scene.height(p[0], p[1])).abs();
        assert!(err < 0.01, "point {p:?} is {err} m off the surface");
        checked += 1;
    }
    checked
}

#[test]
fn depth_reprojects_onto_a_tilted_plane() {
    let scene = TestScene::plane(300.0, 5.0, 0.1, 0.05);
    let k = small_camera();
    let pose = tilted_north([150.0, 100.0, 80.0], 20.0);
    let n = assert_depth_on_surface(&scene, &pose, &k, 0.0);
    assert_eq!(n, (k.width * k.height) as usize);
}

#[test]
fn depth_reprojects_onto_a_box_scene() {
    let scene = TestScene::plane(200.0, 0.0, 0.0, 0.0).with_block(Block {
        min: [95.0, 110.0],
        max: [110.0, 125.0],
        top: 20.0,
    });
    let k = small_camera();
    let pose = tilted_north([100.0, 80.0, 70.0], 20.0);
    let n = assert_depth_on_surface(&scene, &pose, &k, 2.0);
    assert!(n > 9000, "{n}");
}

fn occlusion_setup() -> (TestScene, Pose, Intrinsics) {
    let scene = TestScene::plane(300.0, 0.0, 0.0, 0.0).with_block(Block {
        min: [95.0, 115.0],
        max: [105.0, 125.0],
        top: 30.0,
    });
    (
        scene,
        tilted_north([100.0, 60.0, 60.0], 45.0),
        small_camera(),
    )
}

#[test]
fn a_tall_box_hides_the_ground_behind_it() {
    let (scene, pose, k) = occlusion_setup();
    let out = render(&scene, &pose, &k, &RenderParams::default()).unwrap();
    let g = out.window_gsd;
    let cam = Camera::new(&pose, &k);
    let (mut roof, mut wall) = (0, 0);
    for r in 0..k.height as usize {
        for c in 0..k.width as usize {
            let (u, v) = (c as f64 + 0.5, r as f64 + 0.5);
            let (s, face) = analytic_hit(&scene, &pose, &k, u, v, 0.0);
            // Rays passing within two cells of the box may catch the
            // one-cell ramps around it: only clear misses count as ground.
            let clear_miss = analytic_hit(&scene, &pose, &k, u, v, 2.0 * g).1.is_none();
            let z = f64::from(out.depth.get(c, r, 0).unwrap());
            let p = cam.at(cam.ray(u, v), s);
            let b = scene.block.unwrap();
            let inner = p[0] > b.min[0] + 2.0 * g && p[0] < b.max[0] - 2.0 * g;
            match face {
                Some(true) if inner && p[1] > b.min[1] + 2.0 * g && p[1] < b.max[1] - 2.0 * g => {
                    assert!((z - s).abs() < 0.01, "roof pixel ({c},{r}): {z} vs {s}");
                    assert_eq!(out.labels.get(c, r, 0), Some(LandCover::Building as u8));
                    roof += 1;
                }
                Some(false) if inner && p[2] > 2.0 && p[2] < 28.0 => {
                    // The wall is a ramp one window cell wide.
                    assert!((z - s).abs() < 2.0 * g, "wall pixel ({c},{r}): {z} vs {s}");
                    // The ground the ray would see without the box is
                    // further than the tolerance: the check discriminates.
                    let ground = (0.0 - cam.c[2]) / cam.ray(u, v)[2];
                    assert!(ground - s > 4.0 * g);
                    wall += 1;
                }
                None if clear_miss => {
                    assert!((z - s).abs() < 0.01, "ground pixel ({c},{r}): {z} vs {s}");
                }
                _ => {}
            }
        }
    }
    assert!(roof > 100 && wall > 100, "roof {roof} wall {wall}");
}

#[test]
fn same_bytes_on_one_and_two_threads() {
    let (scene, pose, k) = occlusion_setup();
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| render(&scene, &pose, &k, &RenderParams::default()).unwrap())
    };
    let (a, b, c) = (run(1), run(2), run(2));
    for o in [&b, &c] {
        assert_eq!(a.rgb.data, o.rgb.data);
        assert_eq!(a.labels.data, o.labels.data);
        let bits = |r: &RenderOutput| r.depth.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a), bits(o));
    }
}

/// The number just before `what` in a message.
fn count(msg: &str, what: &str) -> usize {
    let Some(end) = msg.find(what) else {
        panic!("{what:?} not in {msg:?}")
    };
    let start = msg[..end].rfind(' ').map_or(0, |i| i + 1);
    msg[start..end].parse().unwrap()
}

fn frame_reason(r: Result<RenderOutput>) -> String {
    match r {
        Err(Error::Frame { reason, .. }) => reason,
        other => panic!("expected a frame error, got {other:?}"),
    }
}

#[test]
fn bad_frames_are_errors() {
    let scene = TestScene::plane(200.0, 10.0, 0.0, 0.0);
    let k = small_camera();
    let p = RenderParams::default();
    let below = frame_reason(render(&scene, &nadir([100.0, 100.0, 5.0]), &k, &p));
    assert!(below.contains("below ground"), "{below}");
    let outside = frame_reason(render(&scene, &nadir([-10.0, 100.0, 50.0]), &k, &p));
    assert!(outside.contains("outside the map"), "{outside}");
    // Near the west edge, looking west: most pixels see beyond the map.
    let west = look([5.0, 100.0, 50.0], [-0.5, 0.0, -1.0], [-1.0, 0.0, 0.0]);
    let r = frame_reason(render(&scene, &west, &k, &p));
    let n_outside = count(&r, " px look outside the map");
    assert!(n_outside > 128 * 96 / 2, "{r}");
    assert_eq!(count(&r, " px see sky"), 0, "{r}");
    // Looking at the horizon: half of the image is sky.
    let horizon = look([100.0, 5.0, 20.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]);
    let r = frame_reason(render(&scene, &horizon, &k, &p));
    assert!(count(&r, " px see sky") >= 128 * 48, "{r}");
    // The same view with a low enough threshold renders, with NaN depth and
    // background colour in the sky.
    let lax = RenderParams {
        min_coverage: 0.3,
        far: 500.0,
        background: [1, 2, 3],
        ..p.clone()
    };
    let out = render(&scene, &horizon, &k, &lax).unwrap();
    assert!(out.coverage > 0.3 && out.coverage < 0.6, "{}", out.coverage);
    assert!(out.depth.get(0, 0, 0).unwrap().is_nan());
    assert_eq!(out.rgb.data[..3], [1, 2, 3]);
    assert!(out.depth.get(0, 95, 0).unwrap().is_finite());
    // Parameters.
    for bad in [
        RenderParams {
            near: 0.0,
            ..p.clone()
        },
        RenderParams {
            far: 0.1,
            ..p.clone()
        },
        RenderParams {
            min_coverage: 1.5,
            ..p.clone()
        },
        RenderParams {
            window_gsd: Some(-1.0),
            ..p.clone()
        },
    ] {
        assert!(matches!(
            render(&scene, &nadir([100.0, 100.0, 50.0]), &k, &bad),
            Err(Error::InvalidParams(_))
        ));
    }
    // An explicit gsd whose window is too large.
    let fine = RenderParams {
        window_gsd: Some(0.001),
        ..p
    };
    assert!(render(&scene, &nadir([100.0, 100.0, 50.0]), &k, &fine).is_err());
}

#[test]
fn visible_cloud_matches_depth_and_noise_model() {
    let scene = TestScene::plane(200.0, 10.0, 0.0, 0.0);
    let k = small_camera();
    let pose = tilted_north([100.0, 100.0, 60.0], 20.0);
    let out = render(&scene, &pose, &k, &RenderParams::default()).unwrap();
    let world = depth_to_world(&out.depth, &pose, &k);
    let cloud = visible_cloud(&out, &pose, &k, &CloudParams::default());
    cloud.validate().unwrap();
    assert_eq!(cloud.len(), world.len());
    for (a, b) in cloud.positions.iter().zip(&world) {
        for i in 0..3 {
            assert!((a[i] - b[i]).abs() < 1e-9);
        }
        assert!((a[2] - 10.0).abs() < 0.01);
    }
    let colors = cloud.colors.as_ref().unwrap();
    let d = &out.rgb.data;
    assert_eq!(colors[5], [d[15], d[16], d[17]].map(|c| u16::from(c) * 257));
    // Camera frame with stride 4: z equals the depth.
    let cam_cloud = visible_cloud(
        &out,
        &pose,
        &k,
        &CloudParams {
            stride: 4,
            frame: CloudFrame::Camera,
            ..CloudParams::default()
        },
    );
    assert_eq!(cam_cloud.len(), 32 * 24);
    assert!((cam_cloud.positions[33][2] - f64::from(out.depth.get(4, 4, 0).unwrap())).abs() < 1e-9);
    // Noise: range residuals have the model's standard deviation.
    let noise = RangeNoise {
        sigma_m: 0.05,
        sigma_rel: 0.001,
    };
    let noisy = visible_cloud(
        &out,
        &pose,
        &k,
        &CloudParams {
            frame: CloudFrame::Camera,
            range_noise: noise,
            seed: 9,
            ..CloudParams::default()
        },
    );
    let clean = visible_cloud(
        &out,
        &pose,
        &k,
        &CloudParams {
            frame: CloudFrame::Camera,
            ..CloudParams::default()
        },
    );
    let norm = |p: &[f64; 3]| (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    let (mut sum_z2, mut n) = (0.0, 0.0);
    for (a, b) in noisy.positions.iter().zip(&clean.positions) {
        let r = norm(b);
        let sigma = (0.05_f64.powi(2) + (0.001 * r).powi(2)).sqrt();
        sum_z2 += ((norm(a) - r) / sigma).powi(2);
        n += 1.0;
        // Along the ray.
        let cosang = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]) / (norm(a) * r);
        assert!(cosang > 1.0 - 1e-12);
    }
    let var = sum_z2 / n;
    assert!((var - 1.0).abs() < 0.05, "normalised variance {var}");
    let again = visible_cloud(
        &out,
        &pose,
        &k,
        &CloudParams {
            frame: CloudFrame::Camera,
            range_noise: noise,
            seed: 9,
            ..CloudParams::default()
        },
    );
    assert_eq!(again, noisy);
}

//! End-to-end simulator tests: a real scene (Autzen) renders without holes,
//! and a procedural flight folder is complete, valid and deterministic.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use skyloc_core::pose::{Pose, Quat};
use skyloc_io::flight::Flight;
use skyloc_sim::output::{FlightParams, MapExportParams, write_flight};
use skyloc_sim::procedural::{ProceduralParams, ProceduralScene};
use skyloc_sim::real::{RealElevation, RealScene, RealSceneParams};
use skyloc_sim::render::{RenderParams, render};
use skyloc_sim::scene::Scene;
use std::path::Path;

/// A nadir camera at `(x, y)`, `alt` metres above the ground there.
fn nadir(scene: &dyn Scene, x: f64, y: f64, alt: f64) -> Pose {
    let ground = scene.height_at(x, y).unwrap();
    // Camera z forward = world -z, image up (camera -y) = north.
    let q = Quat::from_axis_and_angle([1.0, 0.0, 0.0], std::f64::consts::PI).unwrap();
    Pose::from_rotation_and_center(q, [x, y, ground + alt])
}

#[test]
fn autzen_renders_without_holes_at_120_m() {
    let (Some(ortho), Some(las), Some(wkt)) = (
        skyloc_core::testing::shared_data("autzen/autzen.jpg"),
        skyloc_core::testing::shared_data("autzen/autzen_trim.las"),
        skyloc_core::testing::shared_data("autzen/autzen-srs.wkt"),
    ) else {
        return;
    };
    // The photo's CRS (Oregon Lambert, feet) is in a separate WKT file.
    let wkt = skyloc_core::fsutil::read_text(&wkt).unwrap();
    let scene = RealScene::open(&RealSceneParams {
        ortho: vec![ortho],
        elevation: RealElevation::Cloud {
            path: las,
            cell_m: 5.0,
        },
        crs: Some(skyloc_core::crs::Crs::from_wkt(wkt)),
        ..RealSceneParams::default()
    })
    .unwrap();
    let info = scene.info().clone();
    let c = [
        0.5 * (info.min[0] + info.max[0]),
        0.5 * (info.min[1] + info.max[1]),
    ];
    let k = skyloc_core::camera::Intrinsics::from_fov(512, 384, 60.0).unwrap();
    let out = render(
        &scene,
        &nadir(&scene, c[0], c[1], 120.0),
        &k,
        &RenderParams::default(),
    )
    .unwrap();
    let holes = out.depth.data.iter().filter(|d| !d.is_finite()).count();
    assert_eq!(holes, 0, "{holes} pixels without ground");
    let black = out
        .rgb
        .data
        .chunks_exact(3)
        .filter(|p| p.iter().all(|&v| v == 0))
        .count();
    assert!(black < 512 * 384 / 1000, "{black} black pixels");
    // Depth of a nadir view at 120 m is about 120 m (ground relief aside).
    let mut d: Vec<f32> = out.depth.data.clone();
    d.sort_by(f32::total_cmp);
    let median = f64::from(d[d.len() / 2]);
    assert!((median - 120.0).abs() < 15.0, "median depth {median}");
}

fn small_flight(dir: &Path) -> Flight {
    let scene = ProceduralScene::new(ProceduralParams {
        seed: 11,
        size_m: [500.0, 500.0],
        gsd: 1.0,
        ..ProceduralParams::default()
    })
    .unwrap();
    let mut params = FlightParams::standard().unwrap();
    params.camera = skyloc_core::camera::Intrinsics::from_fov(96, 64, 60.0).unwrap();
    params.map = Some(MapExportParams {
        gsd: None,
        tile_px: 256,
    });
    let traj = skyloc_sim::trajectory::random_views(
        &scene,
        &params.camera,
        &skyloc_sim::trajectory::RandomViewParams {
            n_frames: 4,
            seed: 2,
            altitude_agl_range: [80.0, 120.0],
            ..skyloc_sim::trajectory::RandomViewParams::default()
        },
    )
    .unwrap();
    write_flight(
        &scene,
        &traj,
        &params,
        dir,
        serde_json::Value::Null,
        &|_, _| {},
    )
    .unwrap()
    .flight
}

#[test]
fn procedural_flight_folder_is_complete_and_deterministic() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let fa = small_flight(a.path());
    let fb = small_flight(b.path());
    assert_eq!(fa, fb);
    let read = Flight::read(a.path()).unwrap();
    assert_eq!(read, fa);
    assert!(!fa.frames.is_empty());
    assert!(!fa.map.ortho.is_empty() && !fa.map.dsm.is_empty() && !fa.map.labels.is_empty());
    for f in &fa.frames {
        for rel in std::iter::once(&f.image)
            .chain(&f.depth)
            .chain(&f.cloud)
            .chain(&f.labels)
            .chain(f.variants.values())
        {
            let bytes_a = std::fs::read(a.path().join(rel)).unwrap();
            let bytes_b = std::fs::read(b.path().join(rel)).unwrap();
            assert_eq!(bytes_a, bytes_b, "{rel} differs between runs");
        }
        assert!(f.prior.is_some() && f.caption.as_ref().is_some_and(|c| !c.is_empty()));
        assert!(f.variants.contains_key("night"));
    }
    // The night variant is darker than the clean image.
    let f = &fa.frames[0];
    let clean = image::open(a.path().join(&f.image)).unwrap().to_luma8();
    let night = image::open(a.path().join(&f.variants["night"]))
        .unwrap()
        .to_luma8();
    let mean = |img: &image::GrayImage| {
        img.pixels().map(|p| f64::from(p.0[0])).sum::<f64>() / img.pixels().len() as f64
    };
    assert!(mean(&night) < 0.5 * mean(&clean));
}

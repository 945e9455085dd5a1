use super::*;

fn small(seed: u64) -> ProceduralScene {
    let p = ProceduralParams {
        seed,
        ..ProceduralParams::default()
    };
    ProceduralScene::new(p).unwrap()
}

#[test]
fn same_seed_same_bytes_different_seed_different() {
    let a = small(7)
        .window([800.0, 900.0], [880.0, 960.0], 0.5)
        .unwrap();
    let b = small(7)
        .window([800.0, 900.0], [880.0, 960.0], 0.5)
        .unwrap();
    assert_eq!(a.rgb, b.rgb);
    assert_eq!(
        a.elevation.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
        b.elevation.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
    );
    assert_eq!(a.labels, b.labels);
    let c = small(8)
        .window([800.0, 900.0], [880.0, 960.0], 0.5)
        .unwrap();
    let same = a.rgb.iter().zip(&c.rgb).filter(|(p, q)| p == q).count();
    assert!(same < a.rgb.len() / 10, "{same} of {} equal", a.rgb.len());
    assert!(a.elevation.iter().all(|z| z.is_finite()));
}

#[test]
fn overlapping_windows_agree() {
    let s = small(3);
    let gsd = 0.5;
    let a = s.window([1000.0, 1000.0], [1060.0, 1040.0], gsd).unwrap();
    let b = s.window([1030.0, 1020.0], [1100.0, 1070.0], gsd).unwrap();
    let mut compared = 0;
    for r in 0..b.height {
        for c in 0..b.width {
            let [x, y] = b.pixel_center(c, r);
            let ac = ((x - a.origin[0]) / gsd - 0.5).round();
            let ar = ((a.origin[1] - y) / gsd - 0.5).round();
            if ac < 0.0 || ar < 0.0 || ac >= a.width as f64 || ar >= a.height as f64 {
                continue;
            }
            let (ia, ib) = (ar as usize * a.width + ac as usize, r * b.width + c);
            assert_eq!(a.rgb[ia], b.rgb[ib], "at {x} {y}");
            assert_eq!(a.elevation[ia].to_bits(), b.elevation[ib].to_bits());
            assert_eq!(
                a.labels.as_ref().unwrap()[ia],
                b.labels.as_ref().unwrap()[ib]
            );
            compared += 1;
        }
    }
    assert_eq!(compared, 60 * 40);
}

#[test]
fn height_at_matches_window_samples() {
    let s = small(11);
    let w = s.window([500.0, 1500.0], [560.0, 1540.0], 0.5).unwrap();
    for r in (0..w.height).step_by(7) {
        for c in (0..w.width).step_by(5) {
            let [x, y] = w.pixel_center(c, r);
            let z = s.height_at(x, y).unwrap();
            assert_eq!(z as f32, w.elevation[r * w.width + c], "at {x} {y}");
        }
    }
    assert!(s.height_at(-1.0, 10.0).is_none());
    assert!(s.height_at(f64::NAN, 10.0).is_none());
}

#[test]
fn outside_is_black_nan_unknown() {
    let s = small(1);
    let w = s.window([-20.0, -20.0], [20.0, 20.0], 1.0).unwrap();
    let labels = w.labels.as_ref().unwrap();
    for r in 0..w.height {
        for c in 0..w.width {
            let [x, y] = w.pixel_center(c, r);
            let i = r * w.width + c;
            if x < 0.0 || y < 0.0 {
                assert_eq!(w.rgb[i], [0, 0, 0]);
                assert!(w.elevation[i].is_nan());
                assert_eq!(labels[i], 0);
            } else {
                assert!(w.elevation[i].is_finite());
                assert_ne!(labels[i], 0);
            }
        }
    }
}

/// Label fractions of the default 2 x 2 km scene, sampled every 4 m
/// (labels do not depend on the GSD).
#[test]
fn default_scene_has_every_class() {
    let s = ProceduralScene::new(ProceduralParams::default()).unwrap();
    let w = s.window([0.0, 0.0], [2000.0, 2000.0], 4.0).unwrap();
    let labels = w.labels.as_ref().unwrap();
    let mut counts = [0usize; 9];
    for &l in labels {
        counts[usize::from(l)] += 1;
    }
    let total = labels.len() as f64;
    let mut report = String::new();
    for class in LandCover::ALL {
        let f = counts[class as usize] as f64 / total;
        report += &format!("{}={:.3} ", class.name(), f);
        if class != LandCover::Unknown {
            assert!(f > 0.005, "{} fraction {f}: {report}", class.name());
        }
    }
    println!("class fractions: {report}");
    assert_eq!(counts[0], 0);
    let (lo, hi) = s.info().height_range;
    for &z in &w.elevation {
        assert!(
            f64::from(z) >= lo - 1e-3 && f64::from(z) <= hi + 1e-3,
            "{z} not in {lo}..{hi}"
        );
    }
    // Water is flat.
    let water: Vec<f32> = labels
        .iter()
        .zip(&w.elevation)
        .filter(|(l, _)| **l == LandCover::Water as u8)
        .map(|(_, z)| *z)
        .collect();
    assert!(water.iter().all(|z| *z == water[0]));
}

#[test]
fn objects_rise_above_the_terrain() {
    let s = ProceduralScene::new(ProceduralParams::default()).unwrap();
    let w = s.window([0.0, 0.0], [2000.0, 2000.0], 4.0).unwrap();
    let labels = w.labels.as_ref().unwrap();
    let mut max_above = [0.0f64; 9];
    for r in 0..w.height {
        for c in 0..w.width {
            let i = r * w.width + c;
            let [x, y] = w.pixel_center(c, r);
            let above = f64::from(w.elevation[i]) - s.terrain(x, y).0;
            let l = usize::from(labels[i]);
            max_above[l] = max_above[l].max(above);
        }
    }
    assert!(
        max_above[LandCover::Building as usize] >= 10.0,
        "{max_above:?}"
    );
    // The base is the highest terrain under the footprint.
    assert!(max_above[LandCover::Building as usize] <= MAX_OBJECT_M + 5.0);
    assert!(
        max_above[LandCover::Forest as usize] >= 10.0,
        "{max_above:?}"
    );
    assert!(max_above[LandCover::Field as usize] < 1e-6);
}

#[test]
fn params_are_checked_and_serialisable() {
    let bad = [
        ProceduralParams {
            gsd: 0.1,
            ..Default::default()
        },
        ProceduralParams {
            size_m: [0.0, 10.0],
            ..Default::default()
        },
        ProceduralParams {
            water_fraction: 1.5,
            ..Default::default()
        },
        ProceduralParams {
            field_fraction: 0.8,
            bare_fraction: 0.3,
            ..Default::default()
        },
        ProceduralParams {
            origin: [f64::NAN, 0.0],
            ..Default::default()
        },
    ];
    for p in bad {
        assert!(matches!(
            ProceduralScene::new(p),
            Err(Error::InvalidParams(_))
        ));
    }
    let p = ProceduralParams {
        seed: 42,
        main_road_spacing_m: 500.0,
        ..Default::default()
    };
    let json = serde_json::to_string(&p).unwrap();
    let back: ProceduralParams = serde_json::from_str(&json).unwrap();
    assert_eq!(p, back);
    let partial: ProceduralParams = serde_json::from_str(r#"{"seed": 5}"#).unwrap();
    assert_eq!(partial.seed, 5);
    assert_eq!(partial.size_m, [2000.0, 2000.0]);
}

#[test]
fn no_water_and_no_roads_when_asked() {
    let p = ProceduralParams {
        water_fraction: 0.0,
        main_road_spacing_m: f64::INFINITY,
        urban_fraction: 0.0,
        size_m: [400.0, 400.0],
        ..Default::default()
    };
    let s = ProceduralScene::new(p).unwrap();
    let w = s.window([0.0, 0.0], [400.0, 400.0], 2.0).unwrap();
    let labels = w.labels.unwrap();
    assert!(!labels.contains(&(LandCover::Water as u8)));
    assert!(!labels.contains(&(LandCover::Road as u8)));
    assert!(!labels.contains(&(LandCover::Building as u8)));
}

/// Release throughput: `cargo test --release -p skyloc-sim --lib
/// procedural::tests::throughput -- --ignored --nocapture`.
#[test]
#[ignore]
fn throughput() {
    let s = ProceduralScene::new(ProceduralParams::default()).unwrap();
    let gsd = 0.5;
    let (w, h) = (512.0 * gsd, 384.0 * gsd);
    let mut px = 0usize;
    let start = std::time::Instant::now();
    let mut k = 0;
    while start.elapsed().as_secs_f64() < 3.0 {
        let x0 = 100.0 + (k % 6) as f64 * 280.0;
        let y0 = 100.0 + (k / 6 % 8) as f64 * 220.0;
        let win = s.window([x0, y0], [x0 + w, y0 + h], gsd).unwrap();
        px += win.width * win.height;
        k += 1;
    }
    let dt = start.elapsed().as_secs_f64();
    println!(
        "procedural window 512x384: {:.2} ms each, {:.2} Mpx/s ({} threads)",
        dt / k as f64 * 1e3,
        px as f64 / dt / 1e6,
        rayon::current_num_threads()
    );
}

/// Writes a preview PNG of a window to `$SKYLOC_PREVIEW` (manual check).
#[test]
#[ignore]
fn preview() {
    let Ok(out) = std::env::var("SKYLOC_PREVIEW") else {
        return;
    };
    let s = ProceduralScene::new(ProceduralParams::default()).unwrap();
    let x0: f64 = std::env::var("SKYLOC_PREVIEW_X")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(600.0);
    let y0: f64 = std::env::var("SKYLOC_PREVIEW_Y")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(600.0);
    let g: f64 = std::env::var("SKYLOC_PREVIEW_GSD")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.5);
    let w = s
        .window([x0, y0], [x0 + 384.0 * g, y0 + 384.0 * g], g)
        .unwrap();
    let raw: Vec<u8> = w.rgb.iter().flatten().copied().collect();
    let img = image::RgbImage::from_raw(w.width as u32, w.height as u32, raw).unwrap();
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .unwrap();
    skyloc_core::fsutil::write_bytes_atomic(std::path::Path::new(&out), &bytes).unwrap();
}

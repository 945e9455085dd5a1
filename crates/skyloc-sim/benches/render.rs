//! Criterion benchmark of `render` (RGB + depth + labels, 512 x 384) on a
//! synthetic city, nadir and 30° oblique views from 100 m.
//!
//! Needs `[[bench]] name = "render" harness = false` in the crate's
//! Cargo.toml; `cargo bench -p skyloc-sim --bench render`.

use criterion::{Criterion, criterion_group, criterion_main};
use skyloc_core::camera::Intrinsics;
use skyloc_core::pose::Pose;
use skyloc_sim::Result;
use skyloc_sim::render::{RenderParams, render};
use skyloc_sim::scene::{LandCover, MAX_WINDOW_PIXELS, Scene, SceneInfo, SceneWindow};

/// Flat ground with 20 m x 20 m blocks every 40 m, 5..35 m tall.
#[derive(Debug)]
struct City {
    info: SceneInfo,
}

fn hash(a: i64, b: i64) -> u64 {
    let mut z = (a as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (b as u64).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z ^= z >> 31;
    z.wrapping_mul(0x94D0_49BB_1331_11EB) ^ (z >> 29)
}

impl City {
    fn sample(&self, x: f64, y: f64) -> ([u8; 3], f32, u8) {
        let (bx, by) = ((x / 40.0).floor() as i64, (y / 40.0).floor() as i64);
        let (fx, fy) = (x - bx as f64 * 40.0, y - by as f64 * 40.0);
        let building = fx > 10.0 && fx < 30.0 && fy > 10.0 && fy < 30.0;
        let noise = (hash((x * 4.0).floor() as i64, (y * 4.0).floor() as i64) & 31) as u8;
        if building {
            let top = 5.0 + (hash(bx, by) % 30) as f32;
            (
                [150 + noise, 90 + noise, 80 + noise],
                top,
                LandCover::Building as u8,
            )
        } else {
            (
                [60 + noise, 120 + noise, 50 + noise],
                0.0,
                LandCover::Grass as u8,
            )
        }
    }
}

impl Scene for City {
    fn info(&self) -> &SceneInfo {
        &self.info
    }

    fn window(&self, min: [f64; 2], max: [f64; 2], gsd: f64) -> Result<SceneWindow> {
        let (origin, w, h) = SceneWindow::grid(min, max, gsd, MAX_WINDOW_PIXELS)?;
        let mut win = SceneWindow {
            origin,
            gsd,
            width: w,
            height: h,
            rgb: Vec::with_capacity(w * h),
            elevation: Vec::with_capacity(w * h),
            labels: None,
        };
        let mut labels = Vec::with_capacity(w * h);
        for r in 0..h {
            for c in 0..w {
                let [x, y] = win.pixel_center(c, r);
                let (rgb, z, l) = if self.info.contains(x, y) {
                    self.sample(x, y)
                } else {
                    ([0; 3], f32::NAN, 0)
                };
                win.rgb.push(rgb);
                win.elevation.push(z);
                labels.push(l);
            }
        }
        win.labels = Some(labels);
        Ok(win)
    }

    fn height_at(&self, x: f64, y: f64) -> Option<f64> {
        self.info
            .contains(x, y)
            .then(|| f64::from(self.sample(x, y).1))
    }
}

fn tilted_north(c: [f64; 3], tilt_deg: f64) -> Result<Pose> {
    let t = tilt_deg.to_radians();
    let r = [
        [1.0, 0.0, 0.0],
        [0.0, -t.cos(), -t.sin()],
        [0.0, t.sin(), -t.cos()],
    ];
    Ok(Pose::from_camera_center(&r, c)?)
}

fn bench(c: &mut Criterion) {
    let city = City {
        info: SceneInfo {
            name: "bench city".into(),
            min: [0.0, 0.0],
            max: [2000.0, 2000.0],
            gsd: 0.1,
            height_range: (0.0, 35.0),
            crs: None,
            has_labels: true,
        },
    };
    let (Ok(k), Ok(nadir), Ok(oblique)) = (
        Intrinsics::from_fov(512, 384, 60.0),
        tilted_north([1000.0, 1000.0, 100.0], 0.0),
        tilted_north([1000.0, 1000.0, 100.0], 30.0),
    ) else {
        return;
    };
    let params = RenderParams::default();
    let mut group = c.benchmark_group("render_512x384");
    group.sample_size(20);
    group.bench_function("nadir_100m", |b| {
        b.iter(|| render(&city, &nadir, &k, &params).ok())
    });
    group.bench_function("oblique30_100m", |b| {
        b.iter(|| render(&city, &oblique, &k, &params).ok())
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

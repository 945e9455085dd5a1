//! Timing of `skyloc_sim::render::render` (RGB + depth + labels, 512 x 384)
//! on a synthetic city: nadir and 30° oblique views from 100 m.
//!
//! `cargo run --release -p skyloc-sim --example bench_render` (set
//! `RAYON_NUM_THREADS` to compare thread counts). Prints the mean time per
//! frame of the whole `render` call and of the scene's `window` fetch alone.

use skyloc_core::camera::Intrinsics;
use skyloc_core::pose::Pose;
use skyloc_sim::Result;
use skyloc_sim::render::{RenderParams, render};
use skyloc_sim::scene::{LandCover, MAX_WINDOW_PIXELS, Scene, SceneInfo, SceneWindow};
use std::time::Instant;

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
        let h = hash(bx, by);
        let building = fx > 10.0 && fx < 30.0 && fy > 10.0 && fy < 30.0;
        let fine = hash((x * 4.0).floor() as i64, (y * 4.0).floor() as i64);
        let noise = (fine & 31) as u8;
        if building {
            let top = 5.0 + (h % 30) as f32;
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
    // Rows: camera x (east), y (image down), z (forward) in world axes.
    let r = [
        [1.0, 0.0, 0.0],
        [0.0, -t.cos(), -t.sin()],
        [0.0, t.sin(), -t.cos()],
    ];
    Ok(Pose::from_camera_center(&r, c)?)
}

/// User + system CPU seconds of this process (Linux `/proc/self/stat`,
/// 100 ticks per second); 0 elsewhere. On a loaded machine CPU time is a
/// better measure of the work than wall time.
fn cpu_seconds() -> f64 {
    const TICKS_PER_SECOND: f64 = 100.0;
    let Ok(stat) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // Fields after the parenthesised command name; utime, stime are the
    // 14th and 15th fields overall.
    let Some(rest) = stat.rsplit(')').next() else {
        return 0.0;
    };
    let f: Vec<&str> = rest.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) / TICKS_PER_SECOND
}

fn main() -> Result<()> {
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
    let k = Intrinsics::from_fov(512, 384, 60.0)?;
    let params = RenderParams::default();
    let threads = rayon::current_num_threads();
    let frames = 20;
    for (name, pose) in [
        ("nadir 100 m", tilted_north([1000.0, 1000.0, 100.0], 0.0)?),
        (
            "oblique 30 deg 100 m",
            tilted_north([1000.0, 1000.0, 100.0], 30.0)?,
        ),
    ] {
        let out = render(&city, &pose, &k, &params)?;
        let (t0, c0) = (Instant::now(), cpu_seconds());
        for _ in 0..frames {
            std::hint::black_box(render(&city, &pose, &k, &params)?);
        }
        let per_frame = t0.elapsed().as_secs_f64() / f64::from(frames);
        let cpu_frame = (cpu_seconds() - c0) / f64::from(frames);
        let (t1, c1) = (Instant::now(), cpu_seconds());
        for _ in 0..frames {
            std::hint::black_box(city.window(out.window_min, out.window_max, out.window_gsd)?);
        }
        let fetch = t1.elapsed().as_secs_f64() / f64::from(frames);
        let cpu_fetch = (cpu_seconds() - c1) / f64::from(frames);
        println!(
            "{name}: CPU time per frame {:.1} ms (scene fetch {:.1} ms, renderer {:.1} ms)",
            cpu_frame * 1e3,
            cpu_fetch * 1e3,
            (cpu_frame - cpu_fetch) * 1e3
        );
        let cells = ((out.window_max[0] - out.window_min[0]) / out.window_gsd).round()
            * ((out.window_max[1] - out.window_min[1]) / out.window_gsd).round();
        println!(
            "{name}: {threads} threads: render {:.1} ms/frame ({:.1} frames/s), of which scene window fetch {:.1} ms; renderer alone {:.1} ms ({:.1} frames/s); window gsd {:.3} m, {:.0} cells, coverage {:.3}",
            per_frame * 1e3,
            1.0 / per_frame,
            fetch * 1e3,
            (per_frame - fetch) * 1e3,
            1.0 / (per_frame - fetch),
            out.window_gsd,
            cells,
            out.coverage
        );
    }
    Ok(())
}

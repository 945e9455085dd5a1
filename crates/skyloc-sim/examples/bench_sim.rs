//! Simulator throughput on a 4 km^2 procedural scene: RGB + depth frames
//! per second at 512 x 384 and the peak memory of the process.
//!
//! `cargo run --release -p skyloc-sim --example bench_sim [-- --frames 40]`;
//! threads follow `RAYON_NUM_THREADS`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use skyloc_sim::cache::{CacheParams, CachedScene};
use skyloc_sim::procedural::{ProceduralParams, ProceduralScene};
use skyloc_sim::render::{RenderParams, render};
use skyloc_sim::scene::Scene;
use skyloc_sim::trajectory::{RandomViewParams, random_views};
use std::time::Instant;

/// Scene side, metres (2 km x 2 km = 4 km^2).
const SIDE_M: f64 = 2000.0;

fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| {
                l.split_whitespace()
                    .nth(1)
                    .and_then(|v| v.parse::<f64>().ok())
            })
        })
        .map_or(f64::NAN, |kib| kib / 1024.0)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let frames = args
        .iter()
        .position(|a| a == "--frames")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(40usize);
    let t0 = Instant::now();
    let scene = ProceduralScene::new(ProceduralParams {
        size_m: [SIDE_M, SIDE_M],
        ..ProceduralParams::default()
    })
    .unwrap();
    let setup = t0.elapsed().as_secs_f64();
    let k = skyloc_core::camera::Intrinsics::from_fov(512, 384, 60.0).unwrap();
    let traj = random_views(
        &scene,
        &k,
        &RandomViewParams {
            n_frames: frames,
            seed: 1,
            ..RandomViewParams::default()
        },
    )
    .unwrap();
    let params = RenderParams::default();
    let threads = rayon::current_num_threads();
    let run = |scene: &dyn Scene, label: &str| {
        let t1 = Instant::now();
        let mut ok = 0usize;
        for f in &traj.frames {
            if render(scene, &f.pose, &k, &params).is_ok() {
                ok += 1;
            }
        }
        let dt = t1.elapsed().as_secs_f64();
        println!(
            "bench_sim: {threads} threads, {label}: {ok}/{} frames 512x384 RGB+depth in {dt:.2} s = {:.1} frames/s, peak RSS {:.0} MiB",
            traj.frames.len(),
            ok as f64 / dt,
            peak_rss_mib()
        );
    };
    if !args.iter().any(|a| a == "--cached-only") {
        run(
            &scene,
            &format!("procedural, uncached (setup {setup:.2} s)"),
        );
    }
    // The flight writer's path: the scene behind the tile cache, warmed
    // over the whole 4 km^2 (what exporting the map does).
    let cached = CachedScene::new(&scene, CacheParams::default()).unwrap();
    let t2 = Instant::now();
    let step = 1024.0 * scene.info().gsd;
    let mut y = 0.0;
    while y < SIDE_M {
        let mut x = 0.0;
        while x < SIDE_M {
            cached
                .window(
                    [x, y],
                    [(x + step).min(SIDE_M), (y + step).min(SIDE_M)],
                    scene.info().gsd,
                )
                .unwrap();
            x += step;
        }
        y += step;
    }
    let warm = t2.elapsed().as_secs_f64();
    println!(
        "bench_sim: {threads} threads, cache warm-up over 4 km^2 in {warm:.1} s ({:.0} MiB cached)",
        cached.cached_bytes() as f64 / (1u64 << 20) as f64
    );
    run(&cached, "procedural behind the warm tile cache");
}

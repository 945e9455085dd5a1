//! Simulator throughput on a 4 km^2 procedural scene: RGB + depth frames
//! per second at 512 x 384 and the peak memory of the process.
//!
//! `cargo run --release -p skyloc-sim --example bench_sim [-- --frames 40]`;
//! threads follow `RAYON_NUM_THREADS`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

use skyloc_sim::procedural::{ProceduralParams, ProceduralScene};
use skyloc_sim::render::{RenderParams, render};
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
    // Warm-up frame.
    if let Some(f) = traj.frames.first() {
        let _ = render(&scene, &f.pose, &k, &params);
    }
    let t1 = Instant::now();
    let mut ok = 0usize;
    for f in &traj.frames {
        if render(&scene, &f.pose, &k, &params).is_ok() {
            ok += 1;
        }
    }
    let dt = t1.elapsed().as_secs_f64();
    let threads = rayon::current_num_threads();
    println!(
        "bench_sim: {threads} threads, 4 km^2 procedural scene (setup {setup:.2} s), {ok}/{} frames 512x384 RGB+depth in {dt:.2} s = {:.1} frames/s, peak RSS {:.0} MiB",
        traj.frames.len(),
        ok as f64 / dt,
        peak_rss_mib()
    );
}

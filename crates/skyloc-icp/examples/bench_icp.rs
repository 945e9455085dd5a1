//! Timing of skyloc-icp on the synthetic room scene (floor, walls, boxes,
//! cylinder; source and target are independent samplings with 1 cm noise;
//! true error 10 deg / 0.5 m; max correspondence 2 m; k = 20), at 1 and 2
//! threads, for each method. Also writes the clouds and the truth as `.npy`
//! to the folder given as the second argument (default
//! `target/icp-bench`) for `benches/peers.py`.
//!
//! `cargo run --release -p skyloc-icp --example bench_icp -- [sizes] [dir]`,
//! sizes comma-separated (default `10000,100000`). With the environment
//! variable `BENCH_VOXEL=0.1` both clouds are voxel-downsampled first and
//! the downsampling time is included in "prepare".
#![allow(missing_docs, clippy::print_stdout)]

use skyloc_core::pose::{Quat, Sim3};
use skyloc_icp::{IcpParams, Method, Target, preprocess, register_prepared, synthetic};
use std::io::Write;
use std::path::Path;
use std::time::Instant;

/// Repetitions per timing (the median is printed).
const REPS: usize = 5;

fn write_npy(path: &Path, rows: &[[f64; 4]]) -> std::io::Result<()> {
    let mut header = format!(
        "{{'descr': '<f8', 'fortran_order': False, 'shape': ({}, 4), }}",
        rows.len()
    );
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    f.write_all(b"\x93NUMPY\x01\x00")?;
    f.write_all(&(header.len() as u16).to_le_bytes())?;
    f.write_all(header.as_bytes())?;
    for r in rows {
        for v in r {
            f.write_all(&v.to_le_bytes())?;
        }
    }
    f.flush()
}

fn write_points(path: &Path, pts: &[[f64; 3]]) -> std::io::Result<()> {
    let rows: Vec<[f64; 4]> = pts.iter().map(|p| [p[0], p[1], p[2], 0.0]).collect();
    write_npy(path, &rows)
}

/// A `/proc/self/status` field in KiB (Linux; 0 elsewhere).
fn status_kib(field: &str) -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with(field))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse().ok())
        })
        .unwrap_or(0)
}

/// Resets the peak RSS (VmHWM) to the current RSS (Linux >= 4.0).
fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let sizes: Vec<usize> = args
        .get(1)
        .map(|s| s.split(',').filter_map(|x| x.parse().ok()).collect())
        .unwrap_or_else(|| vec![10_000, 100_000]);
    let dir = args
        .get(2)
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| "target/icp-bench".into());
    std::fs::create_dir_all(&dir)?;
    let voxel: Option<f64> = std::env::var("BENCH_VOXEL")
        .ok()
        .and_then(|v| v.parse().ok());
    let truth = Sim3::new(
        1.0,
        Quat::from_axis_and_angle([0.3, -0.5, 0.8], 10f64.to_radians())?,
        [0.3, -0.3, 0.3],
    )?;
    {
        let t = truth.translation();
        println!(
            "truth: 10 deg, |t| = {:.3} m",
            (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt()
        );
    }
    println!(
        "| points | threads | method | prepare target ms | prepare source ms | register ms | iterations | rot err deg | trans err mm | peak MiB over input |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for &n in &sizes {
        let target = synthetic::scene(n, 0.01, 1);
        // source = truth⁻¹(sampling 2): registration must return `truth`.
        let source = synthetic::transform_points(&synthetic::scene(n, 0.01, 2), &truth.inverse());
        write_points(&dir.join(format!("target_{n}.npy")), &target)?;
        write_points(&dir.join(format!("source_{n}.npy")), &source)?;
        let m = truth.to_matrix4();
        write_npy(&dir.join("truth.npy"), &m)?;
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()?;
            for method in [Method::PointToPoint, Method::PointToPlane, Method::Gicp] {
                let mut params = IcpParams::new(method);
                params.max_correspondence_distance = 2.0;
                params.max_iterations = 100;
                params.rotation_tolerance = 1e-5;
                params.translation_tolerance = 1e-5;
                // Only the transform-increment criterion, as small_gicp.
                params.relative_rmse = 0.0;
                params.relative_fitness = 0.0;
                let (mut tp, mut sp, mut rt) = (Vec::new(), Vec::new(), Vec::new());
                let mut last = None;
                reset_peak_rss();
                let rss0 = status_kib("VmRSS:");
                for _ in 0..REPS {
                    let out = pool.install(|| -> skyloc_icp::Result<_> {
                        let t0 = Instant::now();
                        let t = match voxel {
                            Some(v) => Target::new(
                                &preprocess::voxel_downsample(&target, v)?,
                                &params.target_options(),
                            )?,
                            None => Target::new(&target, &params.target_options())?,
                        };
                        let t1 = Instant::now();
                        let s = match voxel {
                            Some(v) => Target::new(
                                &preprocess::voxel_downsample(&source, v)?,
                                &params.source_options(),
                            )?,
                            None => Target::new(&source, &params.source_options())?,
                        };
                        let t2 = Instant::now();
                        let r = register_prepared(&s, &t, &params, None)?;
                        let t3 = Instant::now();
                        Ok((t1 - t0, t2 - t1, t3 - t2, r))
                    })?;
                    tp.push(out.0.as_secs_f64() * 1e3);
                    sp.push(out.1.as_secs_f64() * 1e3);
                    rt.push(out.2.as_secs_f64() * 1e3);
                    last = Some(out.3);
                }
                let peak_mib = status_kib("VmHWM:").saturating_sub(rss0) as f64 / 1024.0;
                let Some(r) = last else { continue };
                let (dr, dt, _) = synthetic::transform_error(&truth, &r.transform);
                println!(
                    "| {n} | {threads} | {method:?} | {:.1} | {:.1} | {:.1} | {} | {:.4} | {:.2} | {peak_mib:.1} |",
                    median(tp),
                    median(sp),
                    median(rt),
                    r.iterations,
                    dr,
                    dt * 1e3
                );
            }
        }
    }
    Ok(())
}

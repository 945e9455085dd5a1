//! Per-frame time of the top-down depth splats, ours against the numpy
//! reference (`benches/reference_depth.py`) run in the same invocation.
//!
//! ```text
//! cargo run --release -p skyloc-dataset --example bench_depth -- \
//!     [--python /work/venv-peers/bin/python] [--points 300000] [--repeat 5]
//! RAYON_NUM_THREADS=1 cargo run --release ...   # one thread
//! cargo run --release ... -- --profile 200        # only ours at K = 11, 200 times (for perf)
//! ```
//!
//! Sweeps K = 5, 11, 21, 41 (half = 2, 5, 10, 20) on a 960 x 540 grid: our
//! box splat is O(W*H) whatever K. With `--python`, the reference is timed
//! at each K (numpy separable shifted sums; scipy `convolve2d` at K = 11) and the
//! Rust GTA / VisLoc compatibility outputs are compared with it pixel by
//! pixel.

use skyloc_dataset::depth::{
    GtaSplatParams, SplatExtent, SplatKernel, SplatParams, VislocSplatParams, gta_splat, splat,
    visloc_splat,
};
use std::error::Error;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

type Res<T> = std::result::Result<T, Box<dyn Error>>;

const HALVES: [usize; 4] = [2, 5, 10, 20];
const GRID_W: usize = 960;
const GRID_H: usize = 540;
const VISLOC_YAW_DEG: f64 = 33.0;

/// A deterministic synthetic frame: rolling terrain with box buildings,
/// 1000 x 600 m, offsets from a camera 300 m above.
fn synthetic_cloud(n: usize) -> Vec<[f64; 3]> {
    let mut s: u64 = 0x1234_5678;
    let mut u = move || {
        s = s
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n)
        .map(|_| {
            let x = u() * 1000.0 - 500.0;
            let y = u() * 600.0 - 300.0;
            let mut z = -300.0 + 8.0 * (x / 90.0).sin() + 5.0 * (y / 60.0).cos();
            let (bx, by) = ((x / 40.0).floor() as i64, (y / 40.0).floor() as i64);
            if (bx * 7 + by * 13).rem_euclid(5) == 0 {
                z += 12.0 + 3.0 * ((bx + by).rem_euclid(4) as f64);
            }
            [x, y, z]
        })
        .collect()
}

/// CPU time of this process (all threads) in ns, from
/// `/proc/self/task/*/schedstat`; 0 where unavailable. On a shared,
/// loaded machine CPU time is a steadier measure than wall time.
fn cpu_ns() -> u64 {
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else {
        return 0;
    };
    dir.flatten()
        .filter_map(|e| std::fs::read_to_string(e.path().join("schedstat")).ok())
        .filter_map(|s| s.split_whitespace().next()?.parse::<u64>().ok())
        .sum()
}

/// `(best wall ms, mean CPU ms, output)` over `repeat` calls after a warm-up.
fn time_ms<T>(repeat: usize, mut f: impl FnMut() -> Res<T>) -> Res<(f64, f64, T)> {
    let mut out = f()?; // warm-up
    let mut best = f64::INFINITY;
    let c0 = cpu_ns();
    for _ in 0..repeat {
        let t = Instant::now();
        out = f()?;
        best = best.min(t.elapsed().as_secs_f64() * 1e3);
    }
    let cpu = (cpu_ns().saturating_sub(c0)) as f64 / 1e6 / repeat.max(1) as f64;
    Ok((best, cpu, out))
}

fn python_ms(python: &str, script: &Path, args: &[String]) -> Res<(f64, f64)> {
    let out = Command::new(python).arg(script).args(args).output()?;
    if !out.status.success() {
        return Err(format!(
            "python reference failed: {}",
            String::from_utf8_lossy(&out.stderr)
        )
        .into());
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().last().ok_or("python printed nothing")?;
    let v: serde_json::Value = serde_json::from_str(line)?;
    match (v["ms_per_frame"].as_f64(), v["cpu_ms_per_frame"].as_f64()) {
        (Some(w), Some(c)) => Ok((w, c)),
        _ => Err("no ms_per_frame in python output".into()),
    }
}

fn diff_u16(a: &[u16], raw: &[u8]) -> (usize, i64) {
    let b: Vec<u16> = raw
        .chunks_exact(2)
        .map(|c| u16::from_le_bytes([c[0], c[1]]))
        .collect();
    if a.len() != b.len() {
        return (usize::MAX, i64::MAX);
    }
    let mut n = 0;
    let mut m = 0;
    for (x, y) in a.iter().zip(&b) {
        let d = (i64::from(*x) - i64::from(*y)).abs();
        n += usize::from(d != 0);
        m = m.max(d);
    }
    (n, m)
}

fn diff_u8(a: &[u8], b: &[u8]) -> (usize, i64) {
    if a.len() != b.len() {
        return (usize::MAX, i64::MAX);
    }
    let mut n = 0;
    let mut m = 0;
    for (x, y) in a.iter().zip(b) {
        let d = (i64::from(*x) - i64::from(*y)).abs();
        n += usize::from(d != 0);
        m = m.max(d);
    }
    (n, m)
}

fn main() -> Res<()> {
    let mut python: Option<String> = None;
    let mut n_points = 300_000usize;
    let mut repeat = 5usize;
    let mut profile = 0usize;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--python" => python = args.next(),
            "--points" => n_points = args.next().ok_or("--points N")?.parse()?,
            "--repeat" => repeat = args.next().ok_or("--repeat R")?.parse()?,
            "--profile" => profile = args.next().ok_or("--profile N")?.parse()?,
            other => return Err(format!("unknown argument {other}").into()),
        }
    }
    let pts = synthetic_cloud(n_points);
    if profile > 0 {
        let ours = SplatParams {
            width: GRID_W,
            height: GRID_H,
            kernel: SplatKernel::Box { half: 5 },
            ..SplatParams::default()
        };
        let (t, c, _) = time_ms(profile, || Ok(splat(&pts, &ours)?))?;
        println!("ours K = 11, {profile} runs: best wall {t:.2} ms, mean cpu {c:.2} ms");
        return Ok(());
    }
    println!(
        "depth splat bench: {n_points} points, grid {GRID_W} x {GRID_H}, rayon threads {}",
        rayon::current_num_threads()
    );
    let tmp = tempfile::tempdir()?;
    let pts_path = tmp.path().join("points.f64");
    let bytes: Vec<u8> = pts
        .iter()
        .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()))
        .collect();
    std::fs::write(&pts_path, &bytes)?;
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("benches/reference_depth.py");
    let py_args = |variant: &str, half: usize, imp: &str, rep: usize, out: &Path| -> Vec<String> {
        vec![
            "--points".into(),
            pts_path.display().to_string(),
            "--variant".into(),
            variant.into(),
            "--half".into(),
            half.to_string(),
            "--width".into(),
            GRID_W.to_string(),
            "--height".into(),
            GRID_H.to_string(),
            "--yaw".into(),
            VISLOC_YAW_DEG.to_string(),
            "--repeat".into(),
            rep.to_string(),
            "--impl".into(),
            imp.into(),
            "--out".into(),
            out.display().to_string(),
        ]
    };

    println!(
        "\n(wall = best of the repeats; cpu = mean CPU time per frame)\n{:>4} | {:>17} | {:>17} | {:>17} | {:>13}",
        "K", "ours wall/cpu ms", "rust gta wall/cpu", "numpy gta wall/cpu", "speed-up cpu"
    );
    println!("{}", "-".repeat(80));
    for half in HALVES {
        let k = 2 * half + 1;
        let ours = SplatParams {
            width: GRID_W,
            height: GRID_H,
            extent: SplatExtent::FitCloud,
            kernel: SplatKernel::Box { half },
            ..SplatParams::default()
        };
        let (t_ours, c_ours, _) = time_ms(repeat, || Ok(splat(&pts, &ours)?))?;
        let gta = GtaSplatParams {
            width: GRID_W,
            height: GRID_H,
            half_kernel: half,
            ..GtaSplatParams::default()
        };
        let (t_gta, c_gta, img) = time_ms(repeat, || Ok(gta_splat(&pts, &gta)?))?;
        let py = match &python {
            Some(py) => {
                let out = tmp.path().join(format!("gta_{half}.raw"));
                let rep = if half > 5 { 1 } else { repeat.min(3) };
                let ms = python_ms(py, &script, &py_args("gta", half, "numpy", rep, &out))?;
                let (n, m) = diff_u16(&img.data, &std::fs::read(&out)?);
                Some((ms, n, m))
            }
            None => None,
        };
        match py {
            Some(((ms, cms), n, m)) => println!(
                "{k:>4} | {t_ours:>8.2}/{c_ours:>8.2} | {t_gta:>8.2}/{c_gta:>8.2} | {ms:>8.1}/{cms:>8.1} | {:>12.0}x   (rust gta vs numpy: {n} px differ, max {m})",
                cms / c_ours
            ),
            None => println!(
                "{k:>4} | {t_ours:>8.2}/{c_ours:>8.2} | {t_gta:>8.2}/{c_gta:>8.2} | {:>17} |",
                "-"
            ),
        }
    }

    // K = 11 against the scipy convolve2d reference, and
    // the VisLoc variant (13 x 13).
    let gta = GtaSplatParams {
        width: GRID_W,
        height: GRID_H,
        ..GtaSplatParams::default()
    };
    let img = gta_splat(&pts, &gta)?;
    let vis = VislocSplatParams {
        width: GRID_W,
        height: GRID_H,
        ..VislocSplatParams::default()
    };
    let (t_vis, c_vis, vimg) = time_ms(repeat, || Ok(visloc_splat(&pts, VISLOC_YAW_DEG, &vis)?))?;
    println!("\nrust visloc (13 x 13) wall/cpu ms: {t_vis:.2}/{c_vis:.2}");
    if let Some(py) = &python {
        let out = tmp.path().join("gta_scipy.raw");
        let (ms, cms) = python_ms(py, &script, &py_args("gta", 5, "scipy", 1, &out))?;
        let (n, m) = diff_u16(&img.data, &std::fs::read(&out)?);
        println!(
            "python gta K=11 scipy convolve2d wall/cpu ms: {ms:.1}/{cms:.1}; rust gta vs it: {n} px differ (max {m})"
        );
        for imp in ["numpy", "scipy"] {
            let out = tmp.path().join(format!("visloc_{imp}.raw"));
            let (ms, cms) = python_ms(py, &script, &py_args("visloc", 6, imp, 1, &out))?;
            let (n, m) = diff_u8(&vimg.data, &std::fs::read(&out)?);
            println!(
                "python visloc {imp} wall/cpu ms: {ms:.1}/{cms:.1}; rust visloc vs it: {n} px differ (max {m}); cpu speed-up of rust visloc {:.1}x",
                cms / c_vis
            );
        }
    }
    Ok(())
}

//! Pairing benchmark: synthetic GTA-UAV frames (random heights and camera
//! angles over the 24576 px mosaic, zooms 4-7) paired with the GTA window
//! and with the spatial index; with `--python <venv python>` the Python
//! reference (`benches/reference_pairing.py`, shapely) runs on the same
//! frames in the same invocation and the results are compared side by side.
//!
//! ```text
//! cargo run --release -p skyloc-dataset --example bench_pairing -- \
//!     [--frames 2000] [--seed 1] [--python /path/to/venv/bin/python]
//! ```
#![allow(clippy::unwrap_used, clippy::expect_used, missing_docs)]

use rayon::prelude::*;
use skyloc_core::polygon::Polygon;
use skyloc_dataset::footprint::{GtaFootprintInput, gta_footprint_corners};
use skyloc_dataset::gta::{GTA_SATE_LENGTH_PX, game_from_sate_px, sate_px_from_game};
use skyloc_dataset::pairing::{Candidates, FramePairs, PairParams, pair_frame};
use skyloc_dataset::splits::SplitMix64;
use skyloc_dataset::tiles::TileIndex;
use std::collections::BTreeMap;
use std::time::Instant;

struct Frame {
    corners: [[f64; 2]; 4],
    camera: [f64; 2],
}

fn uniform(rng: &mut SplitMix64, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
}

fn frames(n: usize, seed: u64) -> Vec<Frame> {
    let mut rng = SplitMix64::new(seed);
    let side = GTA_SATE_LENGTH_PX as f64;
    (0..n)
        .map(|_| {
            let cam_s = [
                uniform(&mut rng, 0.05 * side, 0.95 * side),
                uniform(&mut rng, 0.05 * side, 0.95 * side),
            ];
            let g = game_from_sate_px(cam_s);
            let input = GtaFootprintInput {
                height: uniform(&mut rng, 90.0, 660.0),
                rot_x: uniform(&mut rng, -90.0, -40.0),
                rot_y: uniform(&mut rng, -5.0, 5.0),
                rot_z: uniform(&mut rng, -180.0, 180.0),
                cx: g[0],
                cy: g[1],
                hfov_deg: 74.0,
                vfov_deg: 59.0,
            };
            let c = gta_footprint_corners(&input).unwrap();
            Frame {
                corners: c.map(sate_px_from_game),
                camera: cam_s,
            }
        })
        .collect()
}

fn run(fr: &[Frame], idx: &TileIndex, params: &PairParams) -> (Vec<FramePairs>, Vec<f64>) {
    let mut out = Vec::with_capacity(fr.len());
    let mut times = Vec::with_capacity(fr.len());
    for f in fr {
        let t = Instant::now();
        let poly = Polygon::convex_hull(&f.corners);
        let p = pair_frame(&poly, f.camera, idx, params).unwrap();
        times.push(t.elapsed().as_secs_f64());
        out.push(p);
    }
    (out, times)
}

type Key = (u32, u32, u32);

fn as_map(p: &FramePairs, idx: &TileIndex) -> (BTreeMap<Key, f64>, BTreeMap<Key, f64>) {
    let k = |t: usize| {
        let r = &idx.tiles[t];
        (r.zoom, r.x, r.y)
    };
    let pos = p.positives.iter().map(|t| (k(t.tile), t.iou)).collect();
    let semi = p
        .pos_semipos(idx)
        .iter()
        .map(|t| (k(t.tile), t.iou))
        .collect();
    (pos, semi)
}

fn py_map(v: &serde_json::Value) -> BTreeMap<Key, f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|e| {
            let a = e.as_array().unwrap();
            (
                (
                    a[0].as_u64().unwrap() as u32,
                    a[1].as_u64().unwrap() as u32,
                    a[2].as_u64().unwrap() as u32,
                ),
                a[3].as_f64().unwrap(),
            )
        })
        .collect()
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let get = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .cloned()
    };
    let n: usize = get("--frames").map_or(2000, |s| s.parse().unwrap());
    let seed: u64 = get("--seed").map_or(1, |s| s.parse().unwrap());
    let python = get("--python");
    let zooms = vec![4, 5, 6, 7];
    let idx = TileIndex::gta_layout(GTA_SATE_LENGTH_PX, &zooms, false).unwrap();
    let fr = frames(n, seed);
    let window = PairParams {
        candidates: Candidates::GtaWindow { radius: 6 },
        zooms: Some(zooms.clone()),
        ..PairParams::default()
    };
    let spatial = PairParams {
        candidates: Candidates::SpatialIndex,
        ..window.clone()
    };
    // Warm the index cache.
    let _ = run(&fr[..fr.len().min(10)], &idx, &spatial);
    let (rw, tw) = run(&fr, &idx, &window);
    let (rs, ts) = run(&fr, &idx, &spatial);
    let sum = |v: &[f64]| v.iter().sum::<f64>();
    let threads = rayon::current_num_threads();
    let t = Instant::now();
    let _par: Vec<FramePairs> = fr
        .par_iter()
        .map(|f| pair_frame(&Polygon::convex_hull(&f.corners), f.camera, &idx, &spatial).unwrap())
        .collect();
    let tpar = t.elapsed().as_secs_f64();
    println!(
        "frames {n}, tiles {} (zooms 4-7, 24576 px), seed {seed}",
        idx.tiles.len()
    );
    println!(
        "rust GtaWindow(6): {:.2} us/frame",
        1e6 * sum(&tw) / n as f64
    );
    println!(
        "rust SpatialIndex: {:.2} us/frame",
        1e6 * sum(&ts) / n as f64
    );
    println!(
        "rust SpatialIndex, rayon {threads} threads: {:.2} us/frame (wall)",
        1e6 * tpar / n as f64
    );
    let missed: usize = rw
        .iter()
        .zip(&rs)
        .map(|(a, b)| b.pos_semipos(&idx).len() - a.pos_semipos(&idx).len())
        .sum();
    println!("pairs found by the spatial index but outside the +-6 window: {missed}");
    let Some(py) = python else {
        println!("(no --python given: skipping the Python reference)");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let job = serde_json::json!({
        "map_px": GTA_SATE_LENGTH_PX, "zooms": zooms, "radius": 6,
        "positive": 0.39, "semi": 0.14, "drop_last": false,
        "frames": fr.iter().map(|f| serde_json::json!({"corners": f.corners, "camera": f.camera})).collect::<Vec<_>>(),
    });
    let jp = dir.path().join("job.json");
    let op = dir.path().join("out.json");
    std::fs::write(&jp, serde_json::to_vec(&job).unwrap()).unwrap();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/reference_pairing.py");
    let status = std::process::Command::new(&py)
        .arg(script)
        .arg(&jp)
        .arg(&op)
        .status()
        .unwrap();
    if !status.success() {
        eprintln!("python reference failed: {status} (is shapely installed?)");
        std::process::exit(1);
    }
    let out: serde_json::Value = serde_json::from_slice(&std::fs::read(&op).unwrap()).unwrap();
    let py_total = out["seconds"].as_f64().unwrap();
    let py_times: Vec<f64> = out["frame_seconds"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let py_frames = out["frames"].as_array().unwrap();
    println!();
    println!(
        "{:>5} | {:>9} {:>9} | {:>9} {:>9} | {:>9} | {:>10} {:>10} {:>7}",
        "frame",
        "pos rs",
        "pos py",
        "semi rs",
        "semi py",
        "max dIoU",
        "rust us",
        "python us",
        "ratio"
    );
    let mut worst = 0.0f64;
    let mut mismatched = 0usize;
    for i in 0..n {
        let (rp, rsemi) = as_map(&rw[i], &idx);
        let pp = py_map(&py_frames[i]["pos"]);
        let psemi = py_map(&py_frames[i]["semipos"]);
        let same = rp.keys().eq(pp.keys()) && rsemi.keys().eq(psemi.keys());
        if !same {
            mismatched += 1;
        }
        let d = rsemi
            .iter()
            .filter_map(|(k, v)| psemi.get(k).map(|w| (v - w).abs()))
            .fold(0.0, f64::max);
        worst = worst.max(d);
        if i < 10 || !same {
            println!(
                "{i:>5} | {:>9} {:>9} | {:>9} {:>9} | {d:>9.1e} | {:>10.2} {:>10.2} {:>7.0}{}",
                rp.len(),
                pp.len(),
                rsemi.len(),
                psemi.len(),
                1e6 * tw[i],
                1e6 * py_times[i],
                py_times[i] / tw[i],
                if same { "" } else { "  MISMATCH" }
            );
        }
    }
    println!();
    println!(
        "frames with different tile sets: {mismatched} of {n}; max |IoU rust - python| = {worst:.2e}"
    );
    println!(
        "python {:.2} us/frame; rust GtaWindow {:.2} us/frame: {:.0}x faster; rust SpatialIndex: {:.0}x",
        1e6 * py_total / n as f64,
        1e6 * sum(&tw) / n as f64,
        py_total / sum(&tw),
        py_total / sum(&ts)
    );
}

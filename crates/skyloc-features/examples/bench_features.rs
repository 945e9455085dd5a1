//! Descriptor extraction speed: the fused (deploy) EffiVGG against the
//! multi-branch graph it came from, tract and (feature `onnxruntime`,
//! `SKYLOC_ORT_LIB`) ONNX Runtime, 1 and 2 threads, images/s at SIZE x SIZE.
//!
//! `cargo run --release -p skyloc-features --example bench_features
//! [--features onnxruntime] -- [FUSED.onnx MULTIBRANCH.onnx] [SIZE [BATCH]]`
//! (a run folder of `skyloc train features` has both files). Without
//! files it times the shipped fused model against a multi-branch graph of
//! the same architecture (seeded weights: the speed does not depend on
//! them), written to a temporary folder. The two graphs are timed in
//! alternation, `ROUNDS` rounds of `REPEAT` calls each, and each one's
//! median round is reported, so load that comes and goes on a shared
//! machine hits both alike. The dev profile
//! builds tract and ort at opt-level 3, so `target/debug/examples/` measures
//! the same kernels.

use std::path::PathBuf;
use std::time::Instant;

use skyloc_features::{Error, Result};
use skyloc_nn::Tensor;
use skyloc_nn::infer::{BackendKind, InferOptions, Model};
use skyloc_nn::rng::SplitMix64;

/// Default input side (issue 7's benchmark size).
const DEFAULT_SIZE: usize = 384;
/// Default images per call.
const DEFAULT_BATCH: usize = 8;
/// Untimed calls.
const WARMUP: usize = 1;
/// Timed calls per round.
const REPEAT: usize = 2;
/// Alternating rounds per graph (the median round counts).
const ROUNDS: usize = 5;
/// Weight seed of the multi-branch graph built when no files are given.
const MULTIBRANCH_SEED: u64 = 1;

/// Removes the temporary folder when dropped.
struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn main() -> Result<()> {
    let mut args: Vec<String> = std::env::args().collect();
    let _tmp;
    // No model files: the first argument, if any, is already the size.
    if args.get(1).is_none_or(|a| a.parse::<usize>().is_ok()) {
        let numbers: Vec<String> = args.iter().skip(1).cloned().collect();
        let dir =
            std::env::temp_dir().join(format!("skyloc-bench-features-{}", std::process::id()));
        std::fs::create_dir_all(&dir).map_err(|e| Error::Param {
            name: "temp dir",
            reason: format!("{}: {e}", dir.display()),
        })?;
        let p = skyloc_features::builtin::params()?;
        let multi_graph = skyloc_features::model::build_train(&p, MULTIBRANCH_SEED)?;
        let (fused, multi) = (
            dir.join("effivgg.onnx"),
            dir.join("effivgg-multibranch.onnx"),
        );
        skyloc_core::fsutil::write_bytes_atomic(&fused, skyloc_features::builtin::MODEL)?;
        skyloc_nn::onnx::write_onnx(&multi_graph, &multi)?;
        println!(
            "shipped fused EffiVGG vs a multi-branch graph of its architecture (seeded weights)"
        );
        args.truncate(1);
        args.push(fused.display().to_string());
        args.push(multi.display().to_string());
        if numbers.is_empty() {
            args.push(
                skyloc_features::builtin::input_size()?
                    .max(DEFAULT_SIZE)
                    .to_string(),
            );
        }
        args.extend(numbers);
        _tmp = TempDir(dir);
    }
    let [_, fused, multi, ..] = args.as_slice() else {
        return Err(Error::Param {
            name: "args",
            reason: "usage: bench_features [FUSED.onnx MULTIBRANCH.onnx] [SIZE [BATCH]]".into(),
        });
    };
    let size = args
        .get(3)
        .and_then(|s| s.parse().ok())
        .unwrap_or(DEFAULT_SIZE);
    let batch = args
        .get(4)
        .and_then(|s| s.parse().ok())
        .unwrap_or(DEFAULT_BATCH);
    let mut rng = SplitMix64::new(1);
    let input = Tensor::new(
        vec![batch, 3, size, size],
        (0..batch * 3 * size * size)
            .map(|_| rng.normal() as f32)
            .collect(),
    )?;
    let mut backends = vec![BackendKind::Tract];
    if cfg!(feature = "onnxruntime") {
        backends.push(BackendKind::OnnxRuntime);
    }
    println!("EffiVGG descriptors, {batch} images of {size}x{size} per call");
    println!("| backend | threads | multi-branch img/s | fused img/s | speed-up |");
    println!("|---|---|---|---|---|");
    for b in backends {
        for threads in [1, 2] {
            let opts = InferOptions {
                backend: b,
                threads,
                ..InferOptions::default()
            };
            let mut models = Vec::new();
            for path in [multi, fused] {
                match Model::load(&PathBuf::from(path), &opts) {
                    Ok(m) => models.push(m),
                    Err(e) => {
                        println!("{b:?} {threads}: skipped ({e})");
                        break;
                    }
                }
            }
            if models.len() < 2 {
                continue;
            }
            for model in &models {
                for _ in 0..WARMUP {
                    model.run(std::slice::from_ref(&input))?;
                }
            }
            let mut rounds = vec![Vec::with_capacity(ROUNDS); models.len()];
            for _ in 0..ROUNDS {
                for (model, times) in models.iter().zip(&mut rounds) {
                    let t = Instant::now();
                    for _ in 0..REPEAT {
                        model.run(std::slice::from_ref(&input))?;
                    }
                    times.push(t.elapsed().as_secs_f64());
                }
            }
            let rates: Vec<f64> = rounds
                .iter_mut()
                .map(|times| {
                    times.sort_by(f64::total_cmp);
                    (REPEAT * batch) as f64 / times[times.len() / 2]
                })
                .collect();
            if let [m, f] = rates.as_slice() {
                println!(
                    "| {} | {threads} | {m:.1} | {f:.1} | {:.2}x |",
                    b.name(),
                    f / m
                );
            }
        }
    }
    Ok(())
}

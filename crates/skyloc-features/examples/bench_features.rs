//! Descriptor extraction speed: the fused (deploy) EffiVGG against the
//! multi-branch graph it came from, tract and (feature `onnxruntime`,
//! `SKYLOC_ORT_LIB`) ONNX Runtime, 1 and 2 threads, images/s at SIZE x SIZE.
//!
//! `cargo run --release -p skyloc-features --example bench_features
//! [--features onnxruntime] -- FUSED.onnx MULTIBRANCH.onnx [SIZE] [BATCH]`
//! (a run folder of `skyloc train features` has both files). The dev profile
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
/// Timed calls.
const REPEAT: usize = 4;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let [_, fused, multi, ..] = args.as_slice() else {
        return Err(Error::Param {
            name: "args",
            reason: "usage: bench_features FUSED.onnx MULTIBRANCH.onnx [SIZE] [BATCH]".into(),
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
            let mut rates = Vec::new();
            for path in [multi, fused] {
                let model = match Model::load(&PathBuf::from(path), &opts) {
                    Ok(m) => m,
                    Err(e) => {
                        println!("{b:?} {threads}: skipped ({e})");
                        break;
                    }
                };
                for _ in 0..WARMUP {
                    model.run(std::slice::from_ref(&input))?;
                }
                let t = Instant::now();
                for _ in 0..REPEAT {
                    model.run(std::slice::from_ref(&input))?;
                }
                rates.push((REPEAT * batch) as f64 / t.elapsed().as_secs_f64());
            }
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

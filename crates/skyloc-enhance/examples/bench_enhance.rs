//! Frames per second of the shipped enhancer on a 512 x 384 frame, tract
//! and (feature `onnxruntime`, `SKYLOC_ORT_LIB`) ONNX Runtime, 1 and 2
//! threads, plus the baselines.
//!
//! `cargo run --release -p skyloc-enhance --example bench_enhance
//! [--features onnxruntime] [-- MODEL.onnx]` (default: the shipped model).
//! The dev profile builds the dependencies (tract, ort) at opt-level 3, so
//! `target/debug/examples/bench_enhance` measures the same kernels.

use std::time::Instant;

use skyloc_enhance::baseline::{ClaheParams, adaptive_gamma, clahe};
use skyloc_enhance::enhance::{BackendKind, EnhanceParams, Enhancer, InferOptions};
use skyloc_enhance::{Frame, Result};
use skyloc_nn::rng::SplitMix64;

const WIDTH: usize = 512;
const HEIGHT: usize = 384;
const WARMUP: usize = 2;
const REPEAT: usize = 10;

fn time(mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    for _ in 0..WARMUP {
        f()?;
    }
    let t = Instant::now();
    for _ in 0..REPEAT {
        f()?;
    }
    Ok(t.elapsed().as_secs_f64() / REPEAT as f64)
}

fn main() -> Result<()> {
    let model = std::env::args().nth(1).map(std::path::PathBuf::from);
    let mut rng = SplitMix64::new(1);
    let data = (0..WIDTH * HEIGHT * 3)
        .map(|_| 0.15 * rng.uniform() as f32)
        .collect();
    let frame = Frame::new(WIDTH, HEIGHT, 3, data)?;
    let params = EnhanceParams {
        gate_luminance: 1.0,
        ..EnhanceParams::default()
    };
    let mut backends = vec![BackendKind::Tract];
    if cfg!(feature = "onnxruntime") {
        backends.push(BackendKind::OnnxRuntime);
    }
    println!("enhance {WIDTH}x{HEIGHT}");
    for b in backends {
        for threads in [1, 2] {
            let opts = InferOptions {
                backend: b,
                threads,
                ..InferOptions::default()
            };
            let loaded = match &model {
                Some(p) => Enhancer::load(p, &opts, params.clone()),
                None => Enhancer::builtin(&opts, params.clone()),
            };
            let enh = match loaded {
                Ok(e) => e,
                Err(e) => {
                    println!("{b:?} {threads} threads: skipped ({e})");
                    continue;
                }
            };
            let s = time(|| enh.enhance(&frame).map(|_| ()))?;
            println!(
                "{b:?} {threads} thread(s): {:.1} ms/frame, {:.1} frames/s",
                s * 1e3,
                1.0 / s
            );
        }
    }
    let g = time(|| adaptive_gamma(&frame, 0.45).map(|_| ()))?;
    let c = time(|| clahe(&frame, &ClaheParams::default()).map(|_| ()))?;
    println!(
        "gamma-adaptive: {:.1} ms/frame; clahe: {:.1} ms/frame",
        g * 1e3,
        c * 1e3
    );
    Ok(())
}

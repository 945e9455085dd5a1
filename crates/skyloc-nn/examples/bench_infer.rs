//! Inference timing of one 3x3 convolution 32 -> 32 on a 1x32x96x96 input
//! with tract and ONNX Runtime, 1 and 2 threads (the anchor in
//! /work/shared/docs/anchors-measured.md).
//!
//! `SKYLOC_ORT_LIB=/path/to/libonnxruntime.so cargo run --release -p skyloc-nn
//! --features onnxruntime --example bench_infer` (ONNX Runtime is skipped with a
//! message when the library or the feature is missing).

use std::time::Instant;

use skyloc_nn::contract::{CONTRACT_VERSION, Dim, ModelContract, TensorSpec};
use skyloc_nn::infer::{BackendKind, InferOptions, Model};
use skyloc_nn::rng::SplitMix64;
use skyloc_nn::{GraphBuilder, Tensor};

/// Channels in and out.
const CHANNELS: usize = 32;
/// Input height and width.
const SIZE: usize = 96;
/// Kernel size.
const KERNEL: usize = 3;
/// Untimed runs before timing (plan building, caches).
const WARMUP: usize = 5;
/// Timed runs; the median is reported.
const RUNS: usize = 50;

fn main() -> skyloc_nn::Result<()> {
    let dynamic = |n: &str| Dim::Dynamic {
        name: n.into(),
        multiple_of: 1,
    };
    let contract = ModelContract {
        version: CONTRACT_VERSION,
        task: "test".into(),
        architecture: "bench-conv3x3".into(),
        inputs: vec![TensorSpec {
            name: "x".into(),
            shape: vec![
                dynamic("N"),
                Dim::Fixed(CHANNELS),
                dynamic("H"),
                dynamic("W"),
            ],
            normalisation: None,
            description: "feature map".into(),
        }],
        outputs: Vec::new(),
        extra: serde_json::Value::Null,
    };
    let mut b = GraphBuilder::new("bench_conv", 1, contract);
    let x = b.input("x", CHANNELS);
    let y = b.conv("conv", &x, CHANNELS, KERNEL, 1, 1, true);
    b.output(&y);
    let graph = b.finish()?;
    let bytes = skyloc_nn::onnx::to_onnx_bytes(&graph)?;

    let mut rng = SplitMix64::new(7);
    let shape = vec![1, CHANNELS, SIZE, SIZE];
    let n = shape.iter().product();
    let input = Tensor::new(shape, (0..n).map(|_| rng.uniform() as f32).collect())?;

    println!("conv {KERNEL}x{KERNEL} {CHANNELS}->{CHANNELS} on 1x{CHANNELS}x{SIZE}x{SIZE}, median of {RUNS}");
    let mut reference: Option<Tensor> = None;
    for backend in [BackendKind::Tract, BackendKind::OnnxRuntime] {
        for threads in [1, 2] {
            let opts = InferOptions {
                backend,
                threads,
                ort_library: None,
            };
            let model = match Model::from_bytes(&bytes, "bench_conv", &opts) {
                Ok(m) => m,
                Err(e) => {
                    println!("{backend:<12} threads {threads}: skipped ({e})");
                    continue;
                }
            };
            let mut out = Vec::new();
            for _ in 0..WARMUP {
                out = model.run(std::slice::from_ref(&input))?;
            }
            let mut times: Vec<f64> = (0..RUNS)
                .map(|_| {
                    let t0 = Instant::now();
                    let r = model.run(std::slice::from_ref(&input));
                    let dt = t0.elapsed().as_secs_f64() * 1e3;
                    r.map(|_| dt)
                })
                .collect::<skyloc_nn::Result<_>>()?;
            times.sort_by(f64::total_cmp);
            let median = times[RUNS / 2];
            let diff = match (&reference, out.first()) {
                (Some(r), Some(o)) => format!(", max diff to tract {:.2e}", r.max_abs_diff(o)?),
                (None, Some(o)) => {
                    reference = Some(o.clone());
                    String::new()
                }
                _ => String::new(),
            };
            println!(
                "{backend:<12} threads {threads}: {median:7.2} ms (min {:.2}){diff}",
                times[0]
            );
        }
    }
    Ok(())
}

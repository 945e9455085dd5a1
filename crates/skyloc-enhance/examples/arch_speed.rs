//! Model-only inference time of enhancer variants (untrained, the speed
//! does not depend on the weights) on one 512 x 384 frame: `arch_speed
//! C0,C1,C2 [C0,C1,C2 ...]` (default: the shipped widths 8,16,32).

use std::time::Instant;

use skyloc_enhance::model::{EnhanceNetParams, build, macs_per_pixel};
use skyloc_nn::Tensor;
use skyloc_nn::infer::{BackendKind, InferOptions, Model};

/// Timed runs per variant.
const RUNS: usize = 5;

fn main() -> skyloc_enhance::Result<()> {
    let mut variants: Vec<[usize; 3]> = std::env::args()
        .skip(1)
        .filter_map(|a| {
            let v: Vec<usize> = a.split(',').filter_map(|x| x.parse().ok()).collect();
            <[usize; 3]>::try_from(v).ok()
        })
        .collect();
    if variants.is_empty() {
        variants.push(EnhanceNetParams::default().channels);
    }
    let x = Tensor::new(vec![1, 3, 384, 512], vec![0.1; 3 * 384 * 512])?;
    for ch in variants {
        let p = EnhanceNetParams {
            channels: ch,
            ..EnhanceNetParams::default()
        };
        let bytes = skyloc_nn::onnx::to_onnx_bytes(&build(&p)?)?;
        let mut line = format!("{ch:?} {:.0} MAC/px:", macs_per_pixel(&p));
        for b in [BackendKind::Tract, BackendKind::OnnxRuntime] {
            for threads in [1, 2] {
                let opts = InferOptions {
                    backend: b,
                    threads,
                    ..InferOptions::default()
                };
                let Ok(m) = Model::from_bytes(&bytes, "variant", &opts) else {
                    continue;
                };
                m.run(std::slice::from_ref(&x))?;
                let t = Instant::now();
                for _ in 0..RUNS {
                    m.run(std::slice::from_ref(&x))?;
                }
                let ms = t.elapsed().as_secs_f64() * 1e3 / RUNS as f64;
                line.push_str(&format!("  {} x{threads} {ms:.1} ms", b.name()));
            }
        }
        println!("{line}");
    }
    Ok(())
}

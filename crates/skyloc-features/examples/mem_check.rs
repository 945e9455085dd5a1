//! Resident memory over training steps of EffiVGG (a leak check):
//! `mem_check MODE STEPS` with MODE `train` (BN batch statistics +
//! backward), `eval` (running statistics + backward) or `forward`.

use candle_core::{Device, Tensor};
use skyloc_features::model::{EffiVggParams, build_train};
use skyloc_nn::train::{AdamW, AdamWParams, CandleGraph};

fn rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/statm")
        .ok()
        .and_then(|s| {
            s.split_whitespace()
                .nth(1)
                .and_then(|v| v.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |pages| pages * 4096.0 / 1e6)
}

fn main() -> skyloc_features::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let mode = args.get(1).map_or("train", String::as_str);
    let steps: usize = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(10);
    let g = build_train(&EffiVggParams::default(), 0)?;
    let model = CandleGraph::new(&g)?;
    let mut opt = AdamW::new(model.trainable(), AdamWParams::default());
    let c = |e: candle_core::Error| skyloc_features::Error::train(e);
    for k in 0..steps {
        let x = Tensor::randn(0f32, 1.0, (16, 3, 128, 128), &Device::Cpu).map_err(c)?;
        let y = model.forward(&[x], mode == "train")?.swap_remove(0);
        let loss = y.sqr().and_then(|t| t.sum_all()).map_err(c)?;
        if mode != "forward" {
            let grads = loss.backward().map_err(c)?;
            opt.step(&grads, 1e-3)?;
        }
        println!("step {k} rss {:.0} MB", rss_mb());
    }
    Ok(())
}

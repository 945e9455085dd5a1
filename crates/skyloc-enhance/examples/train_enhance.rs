//! The same run as `skyloc train enhance` without building the CLI:
//! `cargo run --release -p skyloc-enhance --example train_enhance -- OUT_DIR [STEPS] [BATCH] [THREADS]`.

use std::path::PathBuf;

use skyloc_enhance::train::{TrainEnhanceParams, train_enhancer};

fn main() -> skyloc_enhance::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let out = PathBuf::from(args.get(1).map_or("target/enhance-run", String::as_str));
    let mut p = TrainEnhanceParams::default();
    if let Some(s) = args.get(2).and_then(|s| s.parse().ok()) {
        p.train.steps = s;
    }
    if let Some(b) = args.get(3).and_then(|s| s.parse().ok()) {
        p.train.batch_size = b;
    }
    if let Some(t) = args.get(4).and_then(|s| s.parse().ok()) {
        p.threads = t;
    }
    let r = train_enhancer(&p, &out, &mut |r| {
        eprintln!(
            "step {:>6}  lr {:.2e}  loss {:.4}  {:?}  {:.0} s",
            r.step, r.lr, r.loss, r.metrics, r.seconds
        );
    })?;
    println!("{}", r.heldout.markdown());
    println!(
        "wrote {} ({} steps, final loss {:.4})",
        r.onnx.display(),
        r.steps_run,
        r.final_loss
    );
    Ok(())
}

//! `skyloc train enhance`: trains the low-light enhancer (CPU, candle) and
//! writes enhance.onnx, config.json and metrics.json into the run folder.

use std::path::PathBuf;

use clap::{Args, Subcommand};
use skyloc_enhance::train::{TrainEnhanceParams, train_enhancer};

/// `skyloc train ...`.
#[derive(Debug, Subcommand)]
pub enum TrainCommand {
    /// Train the low-light enhancer on paired synthetic low light.
    Enhance(TrainEnhanceArgs),
}

/// Arguments of `skyloc train enhance`.
#[derive(Debug, Args)]
pub struct TrainEnhanceArgs {
    /// Run folder (resumed when it holds a checkpoint of the same config).
    #[arg(long)]
    pub out: PathBuf,
    /// Training steps.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Batch size.
    #[arg(long)]
    pub batch: Option<usize>,
    /// Seed (data sampling; the network init uses it too).
    #[arg(long)]
    pub seed: Option<u64>,
    /// CPU threads (0 = all).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

/// Runs `skyloc train ...`.
pub fn run(cmd: TrainCommand) -> anyhow::Result<()> {
    match cmd {
        TrainCommand::Enhance(a) => {
            let mut p = TrainEnhanceParams::default();
            if let Some(s) = a.steps {
                p.train.steps = s;
            }
            if let Some(b) = a.batch {
                p.train.batch_size = b;
            }
            if let Some(s) = a.seed {
                p.train.seed = s;
                p.net.seed = s;
            }
            p.threads = a.threads;
            let report = train_enhancer(&p, &a.out, &mut |r| {
                eprintln!(
                    "step {:>6}  lr {:.2e}  loss {:.4}  {}  {:.0} s",
                    r.step,
                    r.lr,
                    r.loss,
                    r.metrics
                        .iter()
                        .map(|(k, v)| format!("{k} {v:.4}"))
                        .collect::<Vec<_>>()
                        .join("  "),
                    r.seconds
                );
            })?;
            println!("{}", report.heldout.markdown());
            println!(
                "wrote {} ({} parameters, {} steps, final loss {:.4})",
                report.onnx.display(),
                report.parameters,
                report.steps_run,
                report.final_loss
            );
        }
    }
    Ok(())
}

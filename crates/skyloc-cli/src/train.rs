//! `skyloc train enhance`: trains the low-light enhancer (CPU, candle) and
//! writes enhance.onnx, config.json and metrics.json into the run folder.
//! `skyloc train features`: trains EffiVGG on a skyloc-dataset folder and
//! writes effivgg.onnx (fused), effivgg-multibranch.onnx, config.json and
//! metrics.json (cross-area results against two baselines).

use std::path::PathBuf;

use clap::{Args, Subcommand};
use skyloc_enhance::train::{TrainEnhanceParams, train_enhancer};
use skyloc_features::train::{TrainFeaturesParams, markdown, train_features};
use skyloc_nn::train::LogRecord;

/// `skyloc train ...`.
#[derive(Debug, Subcommand)]
pub enum TrainCommand {
    /// Train the low-light enhancer on paired synthetic low light.
    Enhance(TrainEnhanceArgs),
    /// Train EffiVGG descriptors for drone -> satellite retrieval.
    Features(TrainFeaturesArgs),
}

/// Arguments of `skyloc train features`.
#[derive(Debug, Args)]
pub struct TrainFeaturesArgs {
    /// Dataset folder written by `skyloc dataset build` (cross-area splits).
    #[arg(long)]
    pub dataset: PathBuf,
    /// Run folder (resumed when it holds a checkpoint of the same config).
    #[arg(long)]
    pub out: PathBuf,
    /// Training steps.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Pairs per batch.
    #[arg(long)]
    pub batch: Option<usize>,
    /// Input side, pixels (a multiple of 32).
    #[arg(long)]
    pub size: Option<usize>,
    /// Seed of the batches and augmentations.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Plain InfoNCE instead of the IoU-weighted one (ablation).
    #[arg(long)]
    pub plain: bool,
    /// No attention operator in any stage (ablation).
    #[arg(long)]
    pub no_attention: bool,
    /// No augmentation (ablation).
    #[arg(long)]
    pub no_augment: bool,
    /// CPU threads (0 = all).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

fn log_line(r: &LogRecord) {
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
    /// Feature channels per pyramid level, full resolution first (e.g. 4,8,16).
    #[arg(long, value_delimiter = ',')]
    pub channels: Option<Vec<usize>>,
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
            if let Some(c) = &a.channels {
                p.net.channels = <[usize; 3]>::try_from(c.as_slice()).map_err(|_| {
                    crate::BadInput(format!("--channels needs 3 values, got {c:?}"))
                })?;
            }
            p.threads = a.threads;
            let report = train_enhancer(&p, &a.out, &mut log_line)?;
            println!("{}", report.heldout.markdown());
            println!(
                "wrote {} ({} parameters, {} steps, final loss {:.4})",
                report.onnx.display(),
                report.parameters,
                report.steps_run,
                report.final_loss
            );
        }
        TrainCommand::Features(a) => {
            let mut p = TrainFeaturesParams::default();
            if let Some(s) = a.steps {
                p.train.steps = s;
            }
            if let Some(b) = a.batch {
                p.train.batch_size = b;
            }
            if let Some(s) = a.size {
                p.size = s;
            }
            if let Some(s) = a.seed {
                p.train.seed = s;
                p.net_seed = s;
            }
            p.weighted = !a.plain;
            p.augment = !a.no_augment;
            if a.no_attention {
                p.net.attention_stages = [false; skyloc_features::model::STAGES];
            }
            p.threads = a.threads;
            let report = train_features(&p, &a.dataset, &a.out, &mut log_line)?;
            println!("{}", markdown(&report.results));
            println!(
                "wrote {} ({} / {} parameters multi-branch / fused, {} steps, final loss {:.4}, \
                 fused vs multi-branch max |diff| {:.2e})",
                a.out.join(skyloc_features::train::DEPLOY_ONNX).display(),
                report.parameters[0],
                report.parameters[1],
                report.steps_run,
                report.final_loss,
                report.reparam_max_abs_diff
            );
        }
    }
    Ok(())
}

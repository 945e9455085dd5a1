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
use skyloc_pose::train::{TrainPoseParams, train_pose};

/// `skyloc train ...`.
#[derive(Debug, Subcommand)]
pub enum TrainCommand {
    /// Train the low-light enhancer on paired synthetic low light.
    Enhance(TrainEnhanceArgs),
    /// Train EffiVGG descriptors for drone -> satellite retrieval.
    Features(TrainFeaturesArgs),
    /// Train the pose head (on the shipped EffiVGG) on rendered flights.
    Pose(TrainPoseArgs),
    /// Build the rendered-view database of a map: the shipped EffiVGG's
    /// descriptor of every frame of the flights, with its pose (views.npy +
    /// views.json; nothing is learned, the views are looked up).
    Views(TrainViewsArgs),
}

/// Arguments of `skyloc train views`.
#[derive(Debug, Args)]
pub struct TrainViewsArgs {
    /// Flight folder(s) rendered over the map (`skyloc sim flight`).
    #[arg(long = "flight", required = true)]
    pub flights: Vec<PathBuf>,
    /// Output folder (views.npy, views.json), e.g. the pose model's folder.
    #[arg(short, long)]
    pub out: PathBuf,
    /// Embed with a `skyloc train features` run (its effivgg.onnx and
    /// config.json) instead of the shipped EffiVGG; `skyloc localize` then
    /// needs the same `--features-run`.
    #[arg(long, value_name = "DIR")]
    pub features_run: Option<PathBuf>,
    /// Inference threads (0 = engine default).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

/// Arguments of `skyloc train pose`.
#[derive(Debug, Args)]
pub struct TrainPoseArgs {
    /// Training flight folder(s) (`skyloc sim flight`), over one map.
    #[arg(long = "flight", required = true)]
    pub flights: Vec<PathBuf>,
    /// Held-out flight folder(s) over the same map, evaluated at the end.
    #[arg(long = "test")]
    pub tests: Vec<PathBuf>,
    /// Run folder (resumed when it holds a checkpoint of the same config).
    #[arg(long)]
    pub out: PathBuf,
    /// Training steps.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Frames per batch (pairs x 2).
    #[arg(long)]
    pub batch: Option<usize>,
    /// Views per training frame (clean, night, augmentations).
    #[arg(long)]
    pub copies: Option<usize>,
    /// Seed of the batches, views and head initialisation.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Final weight of the consistency loss (0: off, the ablation).
    #[arg(long)]
    pub consistency: Option<f64>,
    /// No channel attention (ablation).
    #[arg(long)]
    pub no_attention: bool,
    /// Night renderings among the training views (every other view).
    #[arg(long)]
    pub night: bool,
    /// Average the head's feature maps over the grid (no flattened layout).
    #[arg(long)]
    pub global_pool: bool,
    /// The 180-degree pose augmentation.
    #[arg(long)]
    pub half_turn: bool,
    /// Hidden units of each head's fully connected layer.
    #[arg(long)]
    pub hidden: Option<usize>,
    /// Peak learning rate.
    #[arg(long)]
    pub lr: Option<f64>,
    /// CPU threads (0 = all).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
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
    /// Probability that a training drone frame is replaced by a low-light
    /// render of itself (0 = day frames only).
    #[arg(long, default_value_t = 0.0)]
    pub night: f64,
    /// Share of those low-light frames passed through the shipped enhancer
    /// first.
    #[arg(long, default_value_t = 0.0)]
    pub night_enhanced: f64,
    /// Low-light renders per training frame.
    #[arg(long, default_value_t = skyloc_features::night::DEFAULT_RENDERS)]
    pub night_renders: usize,
    /// Add CLDP (contrastive learning with dynamic prototypes) to the loss
    /// with this weight (off when absent).
    #[arg(long, value_name = "WEIGHT")]
    pub cldp: Option<f64>,
    /// CLDP prototypes per step (at most twice the batch's pairs).
    #[arg(long, default_value_t = skyloc_features::loss::CldpParams::default().prototypes, requires = "cldp")]
    pub cldp_prototypes: usize,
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
            p.night.probability = a.night;
            p.night.enhanced_share = a.night_enhanced;
            p.night.renders = a.night_renders;
            p.cldp = a.cldp.map(|weight| skyloc_features::train::CldpTerm {
                weight,
                loss: skyloc_features::loss::CldpParams {
                    prototypes: a.cldp_prototypes,
                    ..Default::default()
                },
            });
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
        TrainCommand::Views(a) => views(&a)?,
        TrainCommand::Pose(a) => {
            let mut p = TrainPoseParams::default();
            if let Some(s) = a.steps {
                p.train.steps = s;
            }
            if let Some(b) = a.batch {
                p.train.batch_size = b;
            }
            if let Some(c) = a.copies {
                p.copies = c;
            }
            if let Some(s) = a.seed {
                p.train.seed = s;
                p.head_seed = s;
            }
            if let Some(c) = a.consistency {
                p.consistency_weight = c;
            }
            p.head.attention = !a.no_attention;
            p.variants = a.night;
            p.half_turn = a.half_turn;
            p.head.global_pool = a.global_pool;
            if let Some(h) = a.hidden {
                p.head.hidden = h;
            }
            if let Some(lr) = a.lr {
                p.train.lr_max = lr;
            }
            p.threads = a.threads;
            let note = |s: &str| eprintln!("{s}");
            let report = train_pose(&p, &a.flights, &a.tests, &a.out, &mut log_line, &note)?;
            println!("{}", skyloc_pose::eval::markdown(&report.results));
            println!(
                "wrote {} ({} head parameters, {} views of {} frames, final loss {:.4})",
                a.out.join(skyloc_pose::train::POSE_ONNX).display(),
                report.head_parameters,
                report.train_views,
                report.train_frames,
                report.final_loss
            );
        }
    }
    Ok(())
}

fn views(a: &TrainViewsArgs) -> anyhow::Result<()> {
    let opts = crate::enhance::infer_options("tract", a.threads)?;
    let features = crate::embed::retrieval_model(a.features_run.as_deref(), &opts)?;
    let mut progress = |done: usize, total: usize| {
        eprintln!("embedded {done}/{total} views");
    };
    let v = skyloc_pose::views::ViewIndex::build(
        &a.flights,
        &features.model,
        &features.bytes,
        features.size,
        &mut progress,
    )?;
    v.write(&a.out)?;
    println!(
        "wrote {} and {} ({} views, {}-D f16 descriptors)",
        a.out.join(skyloc_pose::views::VIEWS_NPY).display(),
        a.out.join(skyloc_pose::views::VIEWS_JSON).display(),
        v.len(),
        v.meta.dim
    );
    Ok(())
}

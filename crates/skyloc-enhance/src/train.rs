//! Training the enhancer on paired synthetic low light (candle, CPU) and
//! writing the ONNX model, its config and its metrics.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use candle_core::{Device, Tensor as CTensor};
use serde::{Deserialize, Serialize};
use skyloc_nn::infer::{InferOptions, Model};
use skyloc_nn::train::{CandleGraph, LogRecord, StepOutput, TrainConfig, train};

use crate::data::{DataParams, PairedSet, sample_batch};
use crate::enhance::{EnhanceParams, Enhancer};
use crate::eval::{EvalTable, evaluate_with_baselines};
use crate::loss::{LossWeights, loss};
use crate::model::{EnhanceNetParams, build};
use crate::{Error, Result};

/// File name of the exported model in the run folder.
pub const ONNX_FILE: &str = "enhance.onnx";
/// File name of the configuration in the run folder.
pub const CONFIG_FILE: &str = "config.json";
/// File name of the final metrics in the run folder.
pub const METRICS_FILE: &str = "metrics.json";
/// Sub-folder of the rendered-frame cache.
pub const DATA_DIR: &str = "data";

/// Everything a training run needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrainEnhanceParams {
    /// Network size and init seed.
    pub net: EnhanceNetParams,
    /// The rendered data.
    pub data: DataParams,
    /// Loss weights.
    pub loss: LossWeights,
    /// Optimiser, schedule, steps, batch, seed, checkpoints.
    pub train: TrainConfig,
    /// Side of the square training crops (a multiple of 4, >= 16).
    pub crop: usize,
    /// CPU threads (0 = rayon default).
    pub threads: usize,
    /// Seed of the held-out degradations.
    pub eval_seed: u64,
}

/// Default training steps (about 10 minutes on 2 cores, release build).
pub const DEFAULT_STEPS: u64 = 900;
/// Default batch size.
pub const DEFAULT_BATCH: usize = 8;
/// Default crop side.
pub const DEFAULT_CROP: usize = 64;
/// Default peak learning rate.
pub const DEFAULT_LR_MAX: f64 = 3e-3;
/// Default final learning rate.
pub const DEFAULT_LR_MIN: f64 = 1e-4;
/// Default warm-up steps.
pub const DEFAULT_WARMUP: u64 = 50;
/// Default checkpoint interval.
pub const DEFAULT_CHECKPOINT_EVERY: u64 = 250;
/// Default log interval.
pub const DEFAULT_LOG_EVERY: u64 = 25;
/// Default seed of the held-out degradations (owned by [`crate::eval`]).
pub use crate::eval::DEFAULT_EVAL_SEED;
/// Default gradient-norm clip.
pub const DEFAULT_GRAD_CLIP: f64 = 1.0;

impl Default for TrainEnhanceParams {
    fn default() -> Self {
        Self {
            net: EnhanceNetParams::default(),
            data: DataParams::default(),
            loss: LossWeights::default(),
            train: TrainConfig {
                steps: DEFAULT_STEPS,
                batch_size: DEFAULT_BATCH,
                lr_max: DEFAULT_LR_MAX,
                lr_min: DEFAULT_LR_MIN,
                warmup_steps: DEFAULT_WARMUP,
                seed: 0,
                checkpoint_every: DEFAULT_CHECKPOINT_EVERY,
                log_every: DEFAULT_LOG_EVERY,
                grad_clip: Some(DEFAULT_GRAD_CLIP),
                ..TrainConfig::default()
            },
            crop: DEFAULT_CROP,
            threads: 0,
            eval_seed: DEFAULT_EVAL_SEED,
        }
    }
}

/// What a training run produced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainEnhanceReport {
    /// Steps run in this call.
    pub steps_run: u64,
    /// The step the run resumed from, if any.
    pub resumed_from: Option<u64>,
    /// Loss at the last logged step.
    pub final_loss: f64,
    /// Training seconds.
    pub seconds: f64,
    /// Trainable parameters.
    pub parameters: usize,
    /// Training and held-out frames.
    pub frames: [usize; 2],
    /// The held-out evaluation.
    pub heldout: EvalTable,
    /// The exported model.
    pub onnx: PathBuf,
}

fn nn(e: Error) -> skyloc_nn::Error {
    match e {
        Error::Nn(e) => e,
        other => skyloc_nn::Error::Train(other.to_string()),
    }
}

/// Trains the enhancer; writes `run_dir/{enhance.onnx, config.json,
/// metrics.json}` (plus the checkpoint, `metrics.jsonl` and the frame cache).
/// Resumes when the run folder has a checkpoint of the same configuration.
pub fn train_enhancer(
    params: &TrainEnhanceParams,
    run_dir: &Path,
    progress: &mut (dyn FnMut(&LogRecord) + Send),
) -> Result<TrainEnhanceReport> {
    if params.crop < 16 || !params.crop.is_multiple_of(crate::model::MULTIPLE_OF) {
        return Err(Error::param(
            "crop",
            format!("{} must be a multiple of 4 and at least 16", params.crop),
        ));
    }
    std::fs::create_dir_all(run_dir).map_err(|source| Error::Io {
        path: run_dir.to_path_buf(),
        source,
    })?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(params.threads)
        .build()
        .map_err(|e| Error::param("threads", e.to_string()))?;
    pool.install(|| run(params, run_dir, progress))
}

fn run(
    params: &TrainEnhanceParams,
    run_dir: &Path,
    progress: &mut (dyn FnMut(&LogRecord) + Send),
) -> Result<TrainEnhanceReport> {
    let set = PairedSet::load_or_render(&params.data, &run_dir.join(DATA_DIR))?;
    let mut graph = build(&params.net)?;
    graph.contract.extra = serde_json::json!({
        "channels": params.net.channels,
        "macs_per_pixel": crate::model::macs_per_pixel(&params.net),
        "trained_by": "skyloc train enhance",
    });
    let parameters = graph.param_count();
    let mut model = CandleGraph::new(&graph)?;
    let (b, s) = (params.train.batch_size, params.crop);
    let weights = params.loss;
    let mut step_fn = |g: &CandleGraph,
                       _step: u64,
                       rng: &mut skyloc_nn::rng::SplitMix64|
     -> skyloc_nn::Result<StepOutput> {
        let (low, clean) = sample_batch(&set.train, b, s, rng).map_err(nn)?;
        let dev = Device::Cpu;
        let x = CTensor::from_vec(low, (b, 3, s, s), &dev).map_err(skyloc_nn::Error::train)?;
        let y = CTensor::from_vec(clean, (b, 3, s, s), &dev).map_err(skyloc_nn::Error::train)?;
        let out = g.forward(&[x], true)?;
        let pred = out
            .first()
            .ok_or_else(|| skyloc_nn::Error::Train("the network has no output".into()))?;
        let parts = loss(pred, &y, &weights).map_err(nn)?;
        let metrics = BTreeMap::from([
            ("l1".to_owned(), parts.l1),
            ("ssim".to_owned(), parts.ssim),
            ("gradient".to_owned(), parts.gradient),
        ]);
        Ok(StepOutput {
            loss: parts.total,
            metrics,
        })
    };
    // The checkpoint also belongs to the network, data and loss settings.
    let mut config = params.train.clone();
    config.context =
        skyloc_nn::train::context_digest(&(&params.net, &params.data, &params.loss, params.crop))?;
    let report = train(&mut model, &config, run_dir, &mut step_fn, progress)?;
    let trained = model.to_graph()?;
    let onnx = run_dir.join(ONNX_FILE);
    skyloc_nn::onnx::write_onnx(&trained, &onnx)?;
    let config =
        serde_json::to_vec_pretty(params).map_err(|e| Error::param("config", e.to_string()))?;
    skyloc_core::fsutil::write_bytes_atomic(&run_dir.join(CONFIG_FILE), &config)?;
    // Evaluate the exported file (what ships), not the candle graph.
    let m = Model::load(&onnx, &InferOptions::default())?;
    let enh = Enhancer::new(
        m,
        EnhanceParams {
            gate_luminance: 1.0,
            ..EnhanceParams::default()
        },
    )?;
    let pairs = set.heldout_pairs(params.eval_seed)?;
    let model_fn = |f: &crate::Frame| Ok(enh.enhance(f)?.0);
    let heldout = evaluate_with_baselines(
        &format!("held-out procedural scene {}", params.data.heldout_seed),
        &pairs,
        Some(&model_fn),
    )?;
    let out = TrainEnhanceReport {
        steps_run: report.steps_run,
        resumed_from: report.resumed_from,
        final_loss: report.final_loss,
        seconds: report.seconds,
        parameters,
        frames: [set.train.len(), set.heldout.len()],
        heldout,
        onnx,
    };
    let metrics =
        serde_json::to_vec_pretty(&out).map_err(|e| Error::param("metrics", e.to_string()))?;
    skyloc_core::fsutil::write_bytes_atomic(&run_dir.join(METRICS_FILE), &metrics)?;
    Ok(out)
}

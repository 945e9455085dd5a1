//! The resumable, seeded training loop.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::checkpoint::{load_checkpoint, save_checkpoint};
use super::graph::{CandleGraph, CandleResult};
use super::optim::{AdamW, AdamWParams};
use super::schedule::CosineSchedule;
use super::write_atomic;
use crate::rng::SplitMix64;
use crate::tensor::Tensor;
use crate::{Error, Result};

/// The run's configuration file in the run folder.
pub const CONFIG_FILE: &str = "config.json";
/// The checkpoint file in the run folder.
pub const CHECKPOINT_FILE: &str = "checkpoint.safetensors";
/// The metrics log (one JSON [`LogRecord`] per line) in the run folder.
pub const METRICS_FILE: &str = "metrics.jsonl";
/// Checkpoint key prefix of parameters and buffers.
const PARAM_PREFIX: &str = "param.";
/// Checkpoint key prefix of the optimizer state.
const OPTIM_PREFIX: &str = "optim.";
/// Metadata key: the config digest.
const META_DIGEST: &str = "config_digest";
/// Metadata key: steps done.
const META_STEP: &str = "step";
/// Metadata key: the graph name.
const META_GRAPH: &str = "graph";
/// Added to the gradient norm before dividing (as PyTorch's `clip_grad_norm_`).
const CLIP_EPS: f64 = 1e-6;

/// Default number of steps.
pub const DEFAULT_STEPS: u64 = 1000;
/// Default batch size.
pub const DEFAULT_BATCH_SIZE: usize = 8;
/// Default peak learning rate.
pub const DEFAULT_LR_MAX: f64 = 1e-3;
/// Default final learning rate.
pub const DEFAULT_LR_MIN: f64 = 1e-5;
/// Default warm-up steps.
pub const DEFAULT_WARMUP_STEPS: u64 = 50;
/// Default checkpoint interval.
pub const DEFAULT_CHECKPOINT_EVERY: u64 = 100;
/// Default log interval.
pub const DEFAULT_LOG_EVERY: u64 = 10;

/// A training run's configuration; its JSON digest identifies the run (a
/// checkpoint resumes only under the same digest).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Total optimiser steps.
    pub steps: u64,
    /// Batch size (for the step function; the loop does not use it).
    pub batch_size: usize,
    /// Peak learning rate.
    pub lr_max: f64,
    /// Final learning rate.
    pub lr_min: f64,
    /// Linear warm-up steps.
    pub warmup_steps: u64,
    /// Optimiser hyper-parameters.
    pub adamw: AdamWParams,
    /// Seed of the per-step data streams.
    pub seed: u64,
    /// Checkpoint every this many steps (and at the end; 0: only at the end).
    pub checkpoint_every: u64,
    /// Log every this many steps (and at the end; 0: only at the end).
    pub log_every: u64,
    /// Clip the global gradient L2 norm to this.
    pub grad_clip: Option<f64>,
    /// What else defines the run (network, data, loss settings): callers
    /// put [`context_digest`] of those here, so that a checkpoint resumes
    /// only under the same ones (empty: only the fields above count).
    #[serde(default)]
    pub context: String,
}

/// The blake3 digest (hex) of `settings` as JSON, for [`TrainConfig::context`].
pub fn context_digest<T: Serialize>(settings: &T) -> Result<String> {
    let j = serde_json::to_vec(settings).map_err(Error::train)?;
    Ok(blake3::hash(&j).to_hex().to_string())
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            steps: DEFAULT_STEPS,
            batch_size: DEFAULT_BATCH_SIZE,
            lr_max: DEFAULT_LR_MAX,
            lr_min: DEFAULT_LR_MIN,
            warmup_steps: DEFAULT_WARMUP_STEPS,
            adamw: AdamWParams::default(),
            seed: 0,
            checkpoint_every: DEFAULT_CHECKPOINT_EVERY,
            log_every: DEFAULT_LOG_EVERY,
            grad_clip: None,
            context: String::new(),
        }
    }
}

impl TrainConfig {
    /// Checks the domains of the fields.
    pub fn validate(&self) -> Result<()> {
        let lr_ok = self.lr_max.is_finite()
            && self.lr_min.is_finite()
            && self.lr_max >= 0.0
            && self.lr_min >= 0.0;
        if !lr_ok {
            return Err(Error::Param {
                name: "lr",
                reason: format!("lr_max {} / lr_min {}", self.lr_max, self.lr_min),
            });
        }
        if self.batch_size == 0 {
            return Err(Error::Param {
                name: "batch_size",
                reason: "must be at least 1".into(),
            });
        }
        if let Some(c) = self.grad_clip
            && !(c.is_finite() && c > 0.0)
        {
            return Err(Error::Param {
                name: "grad_clip",
                reason: format!("{c} is not a positive number"),
            });
        }
        let a = self.adamw;
        let beta_ok = (0.0..1.0).contains(&a.beta1) && (0.0..1.0).contains(&a.beta2);
        let eps_ok = a.eps.is_finite() && a.eps > 0.0;
        let wd_ok = a.weight_decay.is_finite() && a.weight_decay >= 0.0;
        if !(beta_ok && eps_ok && wd_ok) {
            return Err(Error::Param {
                name: "adamw",
                reason: format!("{a:?}"),
            });
        }
        Ok(())
    }

    /// The blake3 digest (hex) of the config's JSON.
    pub fn digest(&self) -> Result<String> {
        let j = serde_json::to_vec(self).map_err(Error::train)?;
        Ok(blake3::hash(&j).to_hex().to_string())
    }

    /// The learning-rate schedule of this config.
    pub fn schedule(&self) -> CosineSchedule {
        CosineSchedule {
            lr_max: self.lr_max,
            lr_min: self.lr_min,
            warmup_steps: self.warmup_steps,
            total_steps: self.steps,
        }
    }
}

/// What a step function returns: the scalar loss (with its autograd graph)
/// and any metrics to log.
#[derive(Debug)]
pub struct StepOutput {
    /// The loss, one element (shape `[]` or `[1]`).
    pub loss: candle_core::Tensor,
    /// Extra metrics of this step.
    pub metrics: BTreeMap<String, f64>,
}

/// One line of `metrics.jsonl`: the means over the steps since the last
/// record (after a resume, since the resume point).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogRecord {
    /// Steps done.
    pub step: u64,
    /// Learning rate of the last step.
    pub lr: f64,
    /// Mean loss.
    pub loss: f64,
    /// Mean of each metric.
    pub metrics: BTreeMap<String, f64>,
    /// Seconds since this `train` call started.
    pub seconds: f64,
}

/// The result of [`train`].
#[derive(Debug, Clone, PartialEq)]
pub struct TrainReport {
    /// Steps run by this call.
    pub steps_run: u64,
    /// The step the run resumed from, if it did.
    pub resumed_from: Option<u64>,
    /// Loss of the last step run (the last logged mean when no step ran;
    /// NaN when there is none).
    pub final_loss: f64,
    /// Wall-clock seconds of this call.
    pub seconds: f64,
    /// Records logged by this call.
    pub history: Vec<LogRecord>,
}

fn due(done: u64, every: u64, total: u64) -> bool {
    done == total || (every > 0 && done.is_multiple_of(every))
}

fn scalar(loss: &candle_core::Tensor) -> Result<f64> {
    let v = loss
        .flatten_all()
        .tr()?
        .to_dtype(candle_core::DType::F64)
        .tr()?
        .to_vec1::<f64>()
        .tr()?;
    match v.as_slice() {
        [x] => Ok(*x),
        _ => Err(Error::Train(format!(
            "the loss has shape {:?}, expected one value",
            loss.dims()
        ))),
    }
}

/// Scales all gradients so that their global L2 norm is at most `max_norm`.
fn clip_grads(
    grads: &mut candle_core::backprop::GradStore,
    vars: &[(String, candle_core::Var)],
    max_norm: f64,
) -> Result<f64> {
    let mut sq = 0.0f64;
    for (_, v) in vars {
        if let Some(g) = grads.get(v.as_tensor()) {
            sq += scalar(&g.sqr().tr()?.sum_all().tr()?)?;
        }
    }
    let norm = sq.sqrt();
    let coef = max_norm / (norm + CLIP_EPS);
    if coef < 1.0 {
        for (_, v) in vars {
            if let Some(g) = grads.get(v.as_tensor()) {
                let scaled = (g.detach() * coef).tr()?;
                grads.insert(v.as_tensor(), scaled);
            }
        }
    }
    Ok(norm)
}

struct Resume {
    step: u64,
}

fn ck_err(path: &Path, reason: impl std::fmt::Display) -> Error {
    Error::Checkpoint {
        path: path.to_path_buf(),
        reason: reason.to_string(),
    }
}

fn resume(path: &Path, digest: &str, model: &mut CandleGraph, opt: &mut AdamW) -> Result<Resume> {
    let (tensors, meta) = load_checkpoint(path)?;
    match meta.get(META_DIGEST) {
        Some(d) if d == digest => {}
        Some(d) => {
            return Err(ck_err(
                path,
                format!(
                    "written under another config (digest {d}, this config {digest}); \
                     use a new run folder or the original config"
                ),
            ));
        }
        None => return Err(ck_err(path, "no config digest in the metadata")),
    }
    let step: u64 = meta
        .get(META_STEP)
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| ck_err(path, "no step in the metadata"))?;
    let mut params = BTreeMap::new();
    let mut state = BTreeMap::new();
    for (k, t) in tensors {
        if let Some(n) = k.strip_prefix(PARAM_PREFIX) {
            params.insert(n.to_owned(), t);
        } else if let Some(n) = k.strip_prefix(OPTIM_PREFIX) {
            state.insert(n.to_owned(), t);
        } else {
            return Err(ck_err(path, format!("unexpected tensor {k}")));
        }
    }
    model.load_params(&params).map_err(|e| ck_err(path, e))?;
    opt.load_state(&state).map_err(|e| ck_err(path, e))?;
    if opt.steps() != step {
        return Err(ck_err(
            path,
            format!("optimizer at step {}, metadata says {step}", opt.steps()),
        ));
    }
    Ok(Resume { step })
}

fn save(path: &Path, digest: &str, step: u64, model: &CandleGraph, opt: &AdamW) -> Result<()> {
    let mut tensors: BTreeMap<String, Tensor> = BTreeMap::new();
    for (k, t) in model.params()? {
        tensors.insert(format!("{PARAM_PREFIX}{k}"), t);
    }
    for (k, t) in opt.state()? {
        tensors.insert(format!("{OPTIM_PREFIX}{k}"), t);
    }
    let meta = BTreeMap::from([
        (META_DIGEST.to_owned(), digest.to_owned()),
        (META_STEP.to_owned(), step.to_string()),
        (META_GRAPH.to_owned(), model.structure().name.clone()),
    ]);
    save_checkpoint(path, &tensors, &meta)
}

/// Keeps the records of `metrics.jsonl` up to `step` (all others are from
/// steps that will be run again); returns the kept records.
fn truncate_metrics(path: &Path, step: u64) -> Result<Vec<LogRecord>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => String::new(),
        Err(e) => return Err(Error::io(path, e)),
    };
    let kept: Vec<LogRecord> = text
        .lines()
        .filter_map(|l| serde_json::from_str::<LogRecord>(l).ok())
        .filter(|r| r.step <= step)
        .collect();
    let mut out = String::new();
    for r in &kept {
        out.push_str(&serde_json::to_string(r).map_err(Error::train)?);
        out.push('\n');
    }
    write_atomic(path, out.as_bytes())?;
    Ok(kept)
}

fn append(path: &Path, r: &LogRecord) -> Result<()> {
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .create(true)
        .open(path)
        .map_err(|e| Error::io(path, e))?;
    let line = serde_json::to_string(r).map_err(Error::train)?;
    writeln!(f, "{line}").map_err(|e| Error::io(path, e))
}

#[derive(Default)]
struct Accumulator {
    steps: u64,
    loss: f64,
    metrics: BTreeMap<String, f64>,
}

/// Trains `model` for `config.steps` AdamW steps with the cosine schedule.
///
/// Step `k` (0-based) calls `step_fn(model, k, rng)` with
/// `rng = SplitMix64::stream(config.seed, k)` (so a resumed run sees the
/// same batches), back-propagates the loss, clips the gradient norm
/// (`grad_clip`), and steps the optimiser with `schedule.lr(k)`.
///
/// `run_dir` gets `config.json`, `metrics.jsonl` and
/// `checkpoint.safetensors` (parameters, buffers, optimizer state, steps
/// done; metadata: the config digest). When the checkpoint exists with the
/// same digest, the run continues from it (metrics truncated to its step);
/// another digest is an [`Error::Checkpoint`]. A non-finite loss is an
/// [`Error::Train`] naming the step. With a fixed candle thread count the
/// same config and seed give a byte-identical checkpoint.
pub fn train(
    model: &mut CandleGraph,
    config: &TrainConfig,
    run_dir: &Path,
    step_fn: &mut dyn FnMut(&CandleGraph, u64, &mut SplitMix64) -> Result<StepOutput>,
    progress: &mut dyn FnMut(&LogRecord),
) -> Result<TrainReport> {
    config.validate()?;
    let t0 = Instant::now();
    let digest = config.digest()?;
    std::fs::create_dir_all(run_dir).map_err(|e| Error::io(run_dir, e))?;
    let ckpt = run_dir.join(CHECKPOINT_FILE);
    let metrics = run_dir.join(METRICS_FILE);
    let mut opt = AdamW::new(model.trainable(), config.adamw);
    let (start, resumed_from, kept) = if ckpt.exists() {
        let r = resume(&ckpt, &digest, model, &mut opt)?;
        let kept = truncate_metrics(&metrics, r.step)?;
        (r.step, Some(r.step), kept)
    } else {
        write_atomic(&metrics, b"")?;
        (0, None, Vec::new())
    };
    let cfg_json = serde_json::to_vec_pretty(config).map_err(Error::train)?;
    write_atomic(&run_dir.join(CONFIG_FILE), &cfg_json)?;

    let schedule = config.schedule();
    let vars = model.trainable();
    let mut history = Vec::new();
    let mut acc = Accumulator::default();
    let mut final_loss = kept.last().map_or(f64::NAN, |r| r.loss);
    for k in start..config.steps {
        let mut rng = SplitMix64::stream(config.seed, k);
        let out = step_fn(model, k, &mut rng)?;
        let loss = scalar(&out.loss)?;
        if !loss.is_finite() {
            return Err(Error::Train(format!("non-finite loss {loss} at step {k}")));
        }
        let mut grads = out.loss.backward().tr()?;
        if let Some(c) = config.grad_clip {
            let norm = clip_grads(&mut grads, &vars, c)?;
            if !norm.is_finite() {
                return Err(Error::Train(format!(
                    "non-finite gradient norm {norm} at step {k}"
                )));
            }
        }
        let lr = schedule.lr(k);
        opt.step(&grads, lr)?;
        final_loss = loss;
        acc.steps += 1;
        acc.loss += loss;
        for (m, v) in out.metrics {
            *acc.metrics.entry(m).or_default() += v;
        }
        let done = k + 1;
        if due(done, config.log_every, config.steps) {
            let n = acc.steps as f64;
            let rec = LogRecord {
                step: done,
                lr,
                loss: acc.loss / n,
                metrics: acc
                    .metrics
                    .iter()
                    .map(|(k, v)| (k.clone(), v / n))
                    .collect(),
                seconds: t0.elapsed().as_secs_f64(),
            };
            append(&metrics, &rec)?;
            progress(&rec);
            history.push(rec);
            acc = Accumulator::default();
        }
        if due(done, config.checkpoint_every, config.steps) {
            save(&ckpt, &digest, done, model, &opt)?;
        }
    }
    Ok(TrainReport {
        steps_run: config.steps.saturating_sub(start),
        resumed_from,
        final_loss,
        seconds: t0.elapsed().as_secs_f64(),
        history,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::graph::{Graph, GraphBuilder};
    use crate::train::graph::tests::contract;
    use candle_core::{Device, Tensor as CTensor};

    const SIDE: usize = 16;

    fn net(with_bn: bool) -> Graph {
        let mut b = GraphBuilder::new("blur", 4, contract());
        let x = b.input("x", 1);
        let mut h = b.conv("c1", &x, 4, 3, 1, 1, true);
        if with_bn {
            h = b.batch_norm("bn", &h);
        }
        let y = b.conv("c2", &h, 1, 1, 1, 1, true);
        b.output(&y);
        b.finish().unwrap()
    }

    /// A batch of random images and their 3x3 box blur (zero padding).
    fn batch(rng: &mut SplitMix64, n: usize) -> (CTensor, CTensor) {
        let data: Vec<f32> = (0..n * SIDE * SIDE).map(|_| rng.uniform() as f32).collect();
        let x = CTensor::from_vec(data, (n, 1, SIDE, SIDE), &Device::Cpu).unwrap();
        let k = CTensor::ones((1, 1, 3, 3), candle_core::DType::F32, &Device::Cpu)
            .unwrap()
            .affine(1.0 / 9.0, 0.0)
            .unwrap();
        let y = x.conv2d(&k, 1, 1, 1, 1).unwrap();
        (x, y)
    }

    fn mse_step(m: &CandleGraph, _k: u64, rng: &mut SplitMix64, n: usize) -> Result<StepOutput> {
        let (x, y) = batch(rng, n);
        let out = m.forward(&[x], true)?;
        let loss = (&out[0] - y).tr()?.sqr().tr()?.mean_all().tr()?;
        let mut metrics = BTreeMap::new();
        metrics.insert("mse".to_owned(), f64::from(loss.to_scalar::<f32>().tr()?));
        Ok(StepOutput { loss, metrics })
    }

    fn config(steps: u64) -> TrainConfig {
        TrainConfig {
            steps,
            batch_size: 4,
            lr_max: 0.02,
            lr_min: 1e-4,
            warmup_steps: 5,
            checkpoint_every: 10,
            log_every: 5,
            grad_clip: Some(10.0),
            ..TrainConfig::default()
        }
    }

    #[test]
    fn train_tiny_net_learns_a_blur() {
        let dir = tempfile::tempdir().unwrap();
        let g = net(false);
        let mut m = CandleGraph::new(&g).unwrap();
        let cfg = config(150);
        let mut first = None;
        let mut logs = 0;
        let rep = train(
            &mut m,
            &cfg,
            dir.path(),
            &mut |m, k, r| {
                let o = mse_step(m, k, r, cfg.batch_size)?;
                if k == 0 {
                    first = Some(o.metrics["mse"]);
                }
                Ok(o)
            },
            &mut |_| logs += 1,
        )
        .unwrap();
        let first = first.unwrap();
        // Evaluate on a fresh batch.
        let (x, y) = batch(&mut SplitMix64::new(999), 8);
        let out = m.forward(&[x], false).unwrap();
        let last = f64::from(
            (&out[0] - y)
                .unwrap()
                .sqr()
                .unwrap()
                .mean_all()
                .unwrap()
                .to_scalar::<f32>()
                .unwrap(),
        );
        assert!(last * 10.0 < first, "loss {first} -> {last}");
        assert_eq!(rep.steps_run, 150);
        assert_eq!(rep.history.len(), 30);
        assert_eq!(logs, 30);
        let lines = std::fs::read_to_string(dir.path().join(METRICS_FILE)).unwrap();
        assert_eq!(lines.lines().count(), 30);
        assert!(dir.path().join(CONFIG_FILE).exists());
    }

    #[test]
    fn train_resume_is_bit_identical() {
        let cfg = config(20);
        let g = net(true);
        let a = tempfile::tempdir().unwrap();
        let mut ma = CandleGraph::new(&g).unwrap();
        train(
            &mut ma,
            &cfg,
            a.path(),
            &mut |m, k, r| mse_step(m, k, r, 4),
            &mut |_| {},
        )
        .unwrap();

        let b = tempfile::tempdir().unwrap();
        let mut mb = CandleGraph::new(&g).unwrap();
        let interrupted = train(
            &mut mb,
            &cfg,
            b.path(),
            &mut |m, k, r| {
                if k == 16 {
                    return Err(Error::Train("interrupted".into()));
                }
                mse_step(m, k, r, 4)
            },
            &mut |_| {},
        );
        assert!(interrupted.is_err());
        // A fresh process: new model from the initial graph.
        let mut mb = CandleGraph::new(&g).unwrap();
        let rep = train(
            &mut mb,
            &cfg,
            b.path(),
            &mut |m, k, r| mse_step(m, k, r, 4),
            &mut |_| {},
        )
        .unwrap();
        assert_eq!(rep.resumed_from, Some(10));
        assert_eq!(rep.steps_run, 10);
        assert_eq!(ma.params().unwrap(), mb.params().unwrap());
        let ca = std::fs::read(a.path().join(CHECKPOINT_FILE)).unwrap();
        let cb = std::fs::read(b.path().join(CHECKPOINT_FILE)).unwrap();
        assert!(ca == cb, "checkpoints differ");
        let steps = |d: &Path| -> Vec<u64> {
            std::fs::read_to_string(d.join(METRICS_FILE))
                .unwrap()
                .lines()
                .map(|l| serde_json::from_str::<LogRecord>(l).unwrap().step)
                .collect()
        };
        assert_eq!(steps(a.path()), vec![5, 10, 15, 20]);
        assert_eq!(steps(b.path()), vec![5, 10, 15, 20]);

        // Another context (network / data settings) in the same folder: refused.
        let other_context = TrainConfig {
            context: context_digest(&"another network").unwrap(),
            ..cfg.clone()
        };
        match train(
            &mut mb,
            &other_context,
            b.path(),
            &mut |m, k, r| mse_step(m, k, r, 4),
            &mut |_| {},
        ) {
            Err(Error::Checkpoint { reason, .. }) => assert!(reason.contains("another config")),
            r => panic!("expected a checkpoint error, got {r:?}"),
        }
        // Another config in the same folder: refused.
        let other = TrainConfig {
            seed: 1,
            ..cfg.clone()
        };
        match train(
            &mut mb,
            &other,
            b.path(),
            &mut |m, k, r| mse_step(m, k, r, 4),
            &mut |_| {},
        ) {
            Err(Error::Checkpoint { reason, .. }) => assert!(reason.contains("another config")),
            r => panic!("expected a checkpoint error, got {r:?}"),
        }
        // A corrupt checkpoint: refused with the file named.
        std::fs::write(b.path().join(CHECKPOINT_FILE), b"garbage").unwrap();
        assert!(matches!(
            train(
                &mut mb,
                &cfg,
                b.path(),
                &mut |m, k, r| mse_step(m, k, r, 4),
                &mut |_| {}
            ),
            Err(Error::Checkpoint { .. })
        ));
    }

    #[test]
    fn train_non_finite_loss_names_the_step() {
        let dir = tempfile::tempdir().unwrap();
        let mut m = CandleGraph::new(&net(false)).unwrap();
        let r = train(
            &mut m,
            &config(10),
            dir.path(),
            &mut |m, k, r| {
                let mut o = mse_step(m, k, r, 2)?;
                if k == 3 {
                    o.loss = (o.loss * f64::NAN).tr()?;
                }
                Ok(o)
            },
            &mut |_| {},
        );
        match r {
            Err(Error::Train(msg)) => assert!(msg.contains("step 3"), "{msg}"),
            r => panic!("expected a training error, got {r:?}"),
        }
        let bad = TrainConfig {
            batch_size: 0,
            ..config(10)
        };
        assert!(
            train(
                &mut m,
                &bad,
                dir.path(),
                &mut |m, k, r| mse_step(m, k, r, 2),
                &mut |_| {}
            )
            .is_err()
        );
    }

    /// Step time of a toy 3-conv net (4x3x64x64, AdamW). Run with
    /// `cargo test --release -p skyloc-nn --lib train_bench -- --ignored --nocapture`.
    #[test]
    #[ignore = "benchmark"]
    fn train_bench_toy_three_conv_step() {
        let mut b = GraphBuilder::new("toy", 1, contract());
        let x = b.input("x", 3);
        let c1 = b.conv("c1", &x, 16, 3, 1, 1, true);
        let r1 = b.relu("r1", &c1);
        let c2 = b.conv("c2", &r1, 16, 3, 1, 1, true);
        let r2 = b.relu("r2", &c2);
        let c3 = b.conv("c3", &r2, 3, 3, 1, 1, true);
        b.output(&c3);
        let mut m = CandleGraph::new(&b.finish().unwrap()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let steps = 30;
        let cfg = TrainConfig {
            steps,
            batch_size: 4,
            checkpoint_every: 0,
            log_every: 0,
            ..TrainConfig::default()
        };
        let mut step = |m: &CandleGraph, _k: u64, r: &mut SplitMix64| {
            let n = 4 * 3 * 64 * 64;
            let data: Vec<f32> = (0..n).map(|_| r.uniform() as f32).collect();
            let x = CTensor::from_vec(data, (4, 3, 64, 64), &Device::Cpu).tr()?;
            let y = m.forward(std::slice::from_ref(&x), true)?;
            let loss = (&y[0] - &x).tr()?.sqr().tr()?.mean_all().tr()?;
            Ok(StepOutput {
                loss,
                metrics: BTreeMap::new(),
            })
        };
        let rep = train(&mut m, &cfg, dir.path(), &mut step, &mut |_| {}).unwrap();
        println!(
            "toy 3-conv train step (4x3x64x64, AdamW, incl. batch generation): {:.1} ms",
            rep.seconds * 1000.0 / steps as f64
        );
    }
}

//! `skyloc train pose`: training the pose head on frozen EffiVGG feature
//! maps of rendered flights, with the spec's loss (translation + beta x
//! orientation + a curriculum-weighted spatial-consistency term on frame
//! pairs), and export of the deployed model.
//!
//! # Data
//!
//! Every training frame gives `copies` views: the clean image, its night
//! rendering (when the flight has a `night` variant and `variants` is on),
//! and photometric augmentations ([`Photometric`]: brightness, contrast,
//! gamma, noise, blur) of either. With `half_turn`, a view is turned
//! upside down with probability 1/2 and its pose rotated 180 degrees about
//! the optical axis ([`half_turn_pose`], exact): the pose-level
//! augmentation. Dense random views of the scene (the simulator's random
//! trajectory) are the other pose-level augmentation: no two training
//! poses repeat. The backbone is frozen (the shipped EffiVGG), so the
//! stage outputs of every view are computed once, with the deployed
//! backbone, and only the head trains.
//!
//! # Loss
//!
//! For a batch of `P` pairs `(i, j)` of nearby frames (`j` among the
//! `neighbours` closest camera centres of `i`):
//!
//! - `L_t = mean |p - p_gt|_1` over the normalised centres,
//! - `L_q = mean min(|q - q_gt|_1, |q + q_gt|_1)` (sign-invariant; `q`
//!   unit by construction),
//! - `L_c = mean ||P_i^-1 P_j - P*_i^-1 P*_j||_F` with `P = [R^T | C]` the
//!   camera-to-world pose, i.e. `P_i^-1 P_j = [R_i R_j^T | R_i (C_j - C_i)]`
//!   (translation in units of `consistency_scale_m`),
//! - `L = L_t + beta L_q + w_c(k) L_c`, `w_c(k) = consistency_weight *
//!   min(1, k / (consistency_ramp * steps))` (the curriculum).
//!
//! Weight regularisation is AdamW's decoupled weight decay; the learning
//! rate is cosine-annealed between `lr_max` and `lr_min` (skyloc-nn).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use candle_core::{D, Device, Tensor as CTensor};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use skyloc_core::pose::Pose;
use skyloc_features::model::EffiVggParams;
use skyloc_nn::infer::{InferOptions, Model};
use skyloc_nn::rng::SplitMix64;
use skyloc_nn::train::{CandleGraph, LogRecord, StepOutput, TrainConfig, train};
use skyloc_nn::{Normalisation, Tensor};

use crate::data::{
    Photometric, PoseSample, half_turn_pose, load_flight, read_rgb, rotate_half_turn,
};
use crate::eval::{PoseRow, evaluate, markdown};
use crate::model::{
    PoseHeadParams, PoseNormalisation, backbone_taps_for, build_head, canonical_quaternion, compose,
};
use crate::regress::PoseRegressor;
use crate::{Error, Result};

/// The deployed model in the run folder.
pub const POSE_ONNX: &str = "pose.onnx";
/// The training parameters in the run folder.
pub const PARAMS_FILE: &str = "params.json";
/// The report in the run folder.
pub const REPORT_FILE: &str = "report.json";
/// The variant used as the night copy and the night evaluation.
pub const NIGHT: &str = "night";
/// Smallest per-axis std of the position normalisation, metres.
const MIN_POSITION_STD_M: f64 = 1.0;
/// Added under the square root of the Frobenius norm (finite gradient at 0).
const FROBENIUS_EPS: f64 = 1e-8;
/// Views per backbone call while precomputing features.
const FEATURE_BATCH: usize = 32;

/// Everything `skyloc train pose` can set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrainPoseParams {
    /// Head architecture and input size.
    pub head: PoseHeadParams,
    /// Seed of the head's initial parameters.
    pub head_seed: u64,
    /// Optimiser, schedule, steps, batch size (pairs x 2), checkpoints.
    pub train: TrainConfig,
    /// Orientation weight `beta`.
    pub beta: f64,
    /// Final weight of the consistency term.
    pub consistency_weight: f64,
    /// Fraction of the steps over which the consistency weight ramps up.
    pub consistency_ramp: f64,
    /// Metres per unit of relative translation in the consistency term.
    pub consistency_scale_m: f64,
    /// Pair partners are drawn among this many nearest frames.
    pub neighbours: usize,
    /// Views per training frame (clean, night, augmentations).
    pub copies: usize,
    /// Use the flights' night renderings as training views.
    pub variants: bool,
    /// Photometric augmentation of the extra views.
    pub augment: bool,
    /// The 180-degree pose augmentation.
    pub half_turn: bool,
    /// Threads (candle and rayon; 0 = all).
    pub threads: usize,
}

impl Default for TrainPoseParams {
    fn default() -> Self {
        Self {
            head: PoseHeadParams::default(),
            head_seed: 0,
            train: TrainConfig {
                steps: 1600,
                batch_size: 64,
                lr_max: 1e-3,
                lr_min: 1e-5,
                warmup_steps: 50,
                grad_clip: Some(5.0),
                checkpoint_every: 250,
                log_every: 25,
                ..TrainConfig::default()
            },
            beta: 2.0,
            consistency_weight: 0.5,
            consistency_ramp: 0.5,
            consistency_scale_m: 100.0,
            neighbours: 8,
            copies: 3,
            variants: false,
            augment: true,
            half_turn: false,
            threads: 2,
        }
    }
}

impl TrainPoseParams {
    /// Checks the domains.
    pub fn validate(&self) -> Result<()> {
        if self.train.batch_size < 2 || !self.train.batch_size.is_multiple_of(2) {
            return Err(Error::param(
                "batch_size",
                format!("{} must be even and >= 2 (pairs)", self.train.batch_size),
            ));
        }
        if self.copies == 0 || self.neighbours == 0 {
            return Err(Error::param("copies/neighbours", "must be >= 1"));
        }
        let finite_pos = |v: f64| v.is_finite() && v >= 0.0;
        if !(finite_pos(self.beta)
            && finite_pos(self.consistency_weight)
            && self.consistency_ramp.is_finite()
            && self.consistency_ramp > 0.0
            && self.consistency_scale_m.is_finite()
            && self.consistency_scale_m > 0.0)
        {
            return Err(Error::param(
                "loss",
                "beta, consistency weight/ramp/scale must be finite, >= 0 (ramp, scale > 0)",
            ));
        }
        Ok(())
    }

    /// The consistency weight at step `k`.
    pub fn consistency_at(&self, k: u64) -> f64 {
        let ramp = (self.consistency_ramp * self.train.steps as f64).max(1.0);
        self.consistency_weight * (k as f64 / ramp).min(1.0)
    }
}

/// What training produced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainPoseReport {
    /// The parameters.
    pub params: TrainPoseParams,
    /// Training flights.
    pub train_flights: Vec<String>,
    /// Training frames.
    pub train_frames: usize,
    /// Training views (frames x copies).
    pub train_views: usize,
    /// Trainable head parameters.
    pub head_parameters: usize,
    /// Seconds spent precomputing features.
    pub feature_seconds: f64,
    /// Seconds of optimisation (this call).
    pub train_seconds: f64,
    /// Final loss.
    pub final_loss: f64,
    /// The position normalisation (map frame).
    pub norm: PoseNormalisation,
    /// Regression-only results on the held-out flights (day, night), and
    /// the training frames (day) for the generalisation gap.
    pub results: Vec<PoseRow>,
}

/// One training view: which frame, its features, its target.
struct View {
    frame: usize,
    centre: [f32; 3],
    quat: [f32; 4],
}

/// The frozen backbone's stage outputs of every view, flat per tap.
struct Bank {
    views: Vec<View>,
    taps: Vec<Vec<f32>>,
    shapes: Vec<[usize; 3]>,
    /// The tap is `[N, D]` (the descriptor), not a feature map.
    flat: Vec<bool>,
}

/// Which image a view is made from.
#[derive(Debug, Clone, Copy)]
enum Source {
    Clean,
    Night,
}

fn plan_views(
    params: &TrainPoseParams,
    samples: &[PoseSample],
    seed: u64,
) -> Vec<(usize, Source, Option<Photometric>, bool, u64)> {
    let mut out = Vec::new();
    for (i, s) in samples.iter().enumerate() {
        let has_night = params.variants && night_image(s).is_some();
        let mut rng = SplitMix64::stream(seed, i as u64);
        for c in 0..params.copies {
            let source = match (c % 2, has_night) {
                (1, true) => Source::Night,
                _ => Source::Clean,
            };
            // The first clean and the first night view are unaugmented.
            let aug = (params.augment && c >= 2).then(|| Photometric::draw(&mut rng));
            let turn = params.half_turn && rng.uniform() < 0.5;
            out.push((i, source, aug, turn, rng.next_u64()));
        }
    }
    out
}

fn precompute(
    params: &TrainPoseParams,
    samples: &[PoseSample],
    norm: &PoseNormalisation,
    taps: &Model,
    input_norm: &Normalisation,
    note: &dyn Fn(&str),
) -> Result<Bank> {
    let plan = plan_views(params, samples, params.train.seed);
    let (w, h) = (params.head.width, params.head.height);
    let mut bank = Bank {
        views: Vec::with_capacity(plan.len()),
        taps: Vec::new(),
        shapes: Vec::new(),
        flat: Vec::new(),
    };
    for (b, chunk) in plan.chunks(FEATURE_BATCH).enumerate() {
        let inputs: Vec<(Vec<f32>, View)> = chunk
            .par_iter()
            .map(
                |&(i, source, aug, turn, seed)| -> Result<(Vec<f32>, View)> {
                    let s = &samples[i];
                    let path = match source {
                        Source::Clean => &s.image,
                        Source::Night => night_image(s).unwrap_or(&s.image),
                    };
                    let mut img = read_rgb(path)?;
                    if let Some(a) = aug {
                        img = a.apply(&img, seed);
                    }
                    let mut x = crate::data::preprocess(&img, w, h, input_norm)?;
                    let pose = if turn {
                        rotate_half_turn(&mut x, w, h);
                        half_turn_pose(&s.pose)?
                    } else {
                        s.pose
                    };
                    let c = norm.normalise(pose.camera_center());
                    let q = canonical_quaternion(pose.rotation.to_array())?.to_array();
                    Ok((
                        x,
                        View {
                            frame: i,
                            centre: c.map(|v| v as f32),
                            quat: q.map(|v| v as f32),
                        },
                    ))
                },
            )
            .collect::<Result<_>>()?;
        let n = inputs.len();
        let mut data = Vec::with_capacity(n * 3 * w * h);
        for (x, _) in &inputs {
            data.extend_from_slice(x);
        }
        let out = taps.run(&[Tensor::new(vec![n, 3, h, w], data)?])?;
        if bank.taps.is_empty() {
            bank.taps = vec![Vec::new(); out.len()];
            bank.flat = out.iter().map(|t| t.shape.len() == 2).collect();
            bank.shapes = out
                .iter()
                .map(|t| match t.shape.as_slice() {
                    &[_, c, th, tw] => Ok([c, th, tw]),
                    &[_, d] => Ok([d, 1, 1]),
                    s => Err(Error::param("backbone", format!("tap shape {s:?}"))),
                })
                .collect::<Result<_>>()?;
        }
        for (k, t) in out.iter().enumerate() {
            bank.taps[k].extend_from_slice(&t.data);
        }
        bank.views.extend(inputs.into_iter().map(|(_, v)| v));
        if b % 20 == 0 {
            note(&format!(
                "features: {}/{} views",
                bank.views.len(),
                plan.len()
            ));
        }
    }
    Ok(bank)
}

/// For each frame, its `k` nearest frames by camera centre (not itself),
/// nearest first (ties by index).
fn neighbours(samples: &[PoseSample], k: usize) -> Vec<Vec<usize>> {
    let c: Vec<[f64; 3]> = samples.iter().map(|s| s.pose.camera_center()).collect();
    (0..c.len())
        .map(|i| {
            let mut d: Vec<(f64, usize)> = (0..c.len())
                .filter(|&j| j != i)
                .map(|j| {
                    let dd: f64 = (0..3).map(|a| (c[i][a] - c[j][a]).powi(2)).sum();
                    (dd, j)
                })
                .collect();
            d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            d.into_iter().take(k).map(|(_, j)| j).collect()
        })
        .collect()
}

fn ct(e: candle_core::Error) -> skyloc_nn::Error {
    skyloc_nn::Error::train(e)
}

/// Rotation matrices `[B, 3, 3]` of quaternions `[B, 4]` (w, x, y, z; unit).
fn rotation_matrices(q: &CTensor) -> candle_core::Result<CTensor> {
    let col = |i: usize| q.narrow(1, i, 1);
    let (w, x, y, z) = (col(0)?, col(1)?, col(2)?, col(3)?);
    let two = |a: &CTensor, b: &CTensor| -> candle_core::Result<CTensor> { (a * b)? * 2.0 };
    let one_minus =
        |a: CTensor, b: CTensor| -> candle_core::Result<CTensor> { ((a + b)? * -1.0)? + 1.0 };
    let (xx, yy, zz) = (two(&x, &x)?, two(&y, &y)?, two(&z, &z)?);
    let (xy, xz, yz) = (two(&x, &y)?, two(&x, &z)?, two(&y, &z)?);
    let (wx, wy, wz) = (two(&w, &x)?, two(&w, &y)?, two(&w, &z)?);
    let r = [
        one_minus(yy.clone(), zz.clone())?,
        (&xy - &wz)?,
        (&xz + &wy)?,
        (&xy + &wz)?,
        one_minus(xx.clone(), zz)?,
        (&yz - &wx)?,
        (&xz - &wy)?,
        (&yz + &wx)?,
        one_minus(xx, yy)?,
    ];
    let b = q.dim(0)?;
    CTensor::cat(&r, 1)?.reshape((b, 3, 3))
}

/// `[R_a R_b^T | R_a (C_b - C_a) / scale]` flattened to `[P, 12]`.
fn relative(
    r: &CTensor,
    c: &CTensor,
    pairs: usize,
    std_over_scale: &CTensor,
) -> candle_core::Result<CTensor> {
    let ra = r.narrow(0, 0, pairs)?;
    let rb = r.narrow(0, pairs, pairs)?;
    let ca = c.narrow(0, 0, pairs)?;
    let cb = c.narrow(0, pairs, pairs)?;
    let rr = ra.matmul(&rb.transpose(1, 2)?.contiguous()?)?;
    let dc = (cb - ca)?.broadcast_mul(std_over_scale)?.unsqueeze(2)?;
    let tr = ra.matmul(&dc)?;
    CTensor::cat(&[rr.reshape((pairs, 9))?, tr.reshape((pairs, 3))?], 1)
}

/// Trains a pose head on the training flights, writes `pose.onnx`,
/// `params.json` and `report.json` into `run_dir` (resumable: the
/// checkpoint there continues under the same settings), and evaluates the
/// deployed model on the held-out flights.
pub fn train_pose(
    params: &TrainPoseParams,
    train_flights: &[PathBuf],
    test_flights: &[PathBuf],
    run_dir: &Path,
    progress: &mut (dyn FnMut(&LogRecord) + Send),
    note: &(dyn Fn(&str) + Sync),
) -> Result<TrainPoseReport> {
    params.validate()?;
    if train_flights.is_empty() {
        return Err(Error::param("flights", "no training flight"));
    }
    std::fs::create_dir_all(run_dir).map_err(|e| Error::io(run_dir, e))?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(params.threads)
        .build()
        .map_err(|e| Error::param("threads", e.to_string()))?;
    pool.install(|| run(params, train_flights, test_flights, run_dir, progress, note))
}

/// The frame's night rendering (the only variant training reads), if any.
fn night_image(s: &PoseSample) -> Option<&Path> {
    s.variants
        .iter()
        .find(|(k, _)| k == NIGHT)
        .map(|(_, p)| p.as_path())
}

/// One training frame as the checkpoint's identity sees it.
#[derive(Debug, PartialEq, Serialize)]
struct FrameIdentity {
    name: String,
    rotation: [f64; 4],
    translation: [f64; 3],
    /// `("image", blake3 of its bytes)`, then `("night", ...)` when night
    /// views are trained on and the frame has one.
    images: Vec<(String, String)>,
}

/// What the training frames are, for the checkpoint's identity: each
/// frame's name, pose (bit for bit) and the digest of its image bytes (and
/// of its night rendering when night views are trained on: the only
/// variant training reads). A flight rendered again at
/// the same path, with other poses or pictures, does not resume a run
/// trained on the old one; the same frames moved to another folder do.
fn training_data_identity(samples: &[PoseSample], variants: bool) -> Result<Vec<FrameIdentity>> {
    let digest = |path: &Path| -> Result<String> {
        let bytes = skyloc_core::fsutil::read_regular(path).map_err(|e| Error::io(path, e))?;
        Ok(blake3::hash(&bytes).to_hex().to_string())
    };
    samples
        .iter()
        .map(|s| {
            let mut images = vec![("image".to_owned(), digest(&s.image)?)];
            if variants && let Some(v) = night_image(s) {
                images.push((NIGHT.to_owned(), digest(v)?));
            }
            Ok(FrameIdentity {
                name: s.name.clone(),
                rotation: s.pose.rotation.to_array(),
                translation: s.pose.translation,
                images,
            })
        })
        .collect()
}

fn run(
    params: &TrainPoseParams,
    train_flights: &[PathBuf],
    test_flights: &[PathBuf],
    run_dir: &Path,
    progress: &mut (dyn FnMut(&LogRecord) + Send),
    note: &(dyn Fn(&str) + Sync),
) -> Result<TrainPoseReport> {
    let mut samples = Vec::new();
    for f in train_flights {
        samples.extend(load_flight(f)?.1);
    }
    if samples.len() < 2 {
        return Err(Error::param("flights", "need at least 2 training frames"));
    }
    let data = training_data_identity(&samples, params.variants)?;
    let centres: Vec<[f64; 3]> = samples.iter().map(|s| s.pose.camera_center()).collect();
    let norm = PoseNormalisation::from_centres(&centres, MIN_POSITION_STD_M)?;
    let backbone = skyloc_features::builtin::graph()?;
    let bparams: EffiVggParams = skyloc_features::builtin::params()?;
    let head_graph = build_head(&params.head, &bparams, &norm, params.head_seed)?;
    let input_norm = head_graph
        .contract
        .input_normalisation()
        .cloned()
        .ok_or_else(|| Error::param("head", "the contract has no normalisation"))?;
    let taps_graph = backbone_taps_for(&backbone, &head_graph)?;
    let taps = Model::from_bytes(
        &skyloc_nn::onnx::to_onnx_bytes(&taps_graph)?,
        "effivgg-taps",
        &InferOptions::default(),
    )?;
    let t0 = std::time::Instant::now();
    let bank = precompute(params, &samples, &norm, &taps, &input_norm, note)?;
    let feature_seconds = t0.elapsed().as_secs_f64();
    note(&format!(
        "features of {} views in {feature_seconds:.1} s",
        bank.views.len()
    ));
    let mut by_frame: Vec<Vec<usize>> = vec![Vec::new(); samples.len()];
    for (v, view) in bank.views.iter().enumerate() {
        by_frame[view.frame].push(v);
    }
    let near = neighbours(&samples, params.neighbours);
    let mut model = CandleGraph::new(&head_graph)?;
    let head_parameters = head_graph.param_count();
    let pairs = params.train.batch_size / 2;
    let dev = Device::Cpu;
    let std_over_scale = CTensor::from_vec(
        norm.std
            .map(|s| (s / params.consistency_scale_m) as f32)
            .to_vec(),
        (1, 3),
        &dev,
    )
    .map_err(Error::train)?;
    let mut step_fn =
        |g: &CandleGraph, step: u64, rng: &mut SplitMix64| -> skyloc_nn::Result<StepOutput> {
            // Anchors first, partners second: rows a and a + P form a pair.
            let mut anchors = Vec::with_capacity(pairs);
            let mut partners = Vec::with_capacity(pairs);
            for _ in 0..pairs {
                let i = (rng.next_u64() % samples.len() as u64) as usize;
                let nb = &near[i];
                let j = nb[(rng.next_u64() % nb.len() as u64) as usize];
                let pick = |f: usize, rng: &mut SplitMix64| {
                    let v = &by_frame[f];
                    v[(rng.next_u64() % v.len() as u64) as usize]
                };
                anchors.push(pick(i, rng));
                partners.push(pick(j, rng));
            }
            let rows: Vec<usize> = anchors.into_iter().chain(partners).collect();
            let b = rows.len();
            let mut inputs = Vec::with_capacity(bank.taps.len());
            for (k, tap) in bank.taps.iter().enumerate() {
                let [c, th, tw] = bank.shapes[k];
                let stride = c * th * tw;
                let mut data = Vec::with_capacity(b * stride);
                for &r in &rows {
                    data.extend_from_slice(&tap[r * stride..(r + 1) * stride]);
                }
                let t = if bank.flat[k] {
                    CTensor::from_vec(data, (b, c), &dev)
                } else {
                    CTensor::from_vec(data, (b, c, th, tw), &dev)
                };
                inputs.push(t.map_err(ct)?);
            }
            let out = g.forward(&inputs, true)?;
            let (p, q) = match out.as_slice() {
                [p, q] => (p, q),
                _ => return Err(skyloc_nn::Error::Train("head: two outputs expected".into())),
            };
            let pg: Vec<f32> = rows.iter().flat_map(|&r| bank.views[r].centre).collect();
            let qg: Vec<f32> = rows.iter().flat_map(|&r| bank.views[r].quat).collect();
            let pg = CTensor::from_vec(pg, (b, 3), &dev).map_err(ct)?;
            let qg = CTensor::from_vec(qg, (b, 4), &dev).map_err(ct)?;
            let lt = (p - &pg)
                .and_then(|d| d.abs())
                .and_then(|d| d.sum(1))
                .and_then(|d| d.mean_all())
                .map_err(ct)?;
            let lq = (|| -> candle_core::Result<CTensor> {
                let minus = (q - &qg)?.abs()?.sum(1)?;
                let plus = (q + &qg)?.abs()?.sum(1)?;
                minus.minimum(&plus)?.mean_all()
            })()
            .map_err(ct)?;
            let lc = (|| -> candle_core::Result<CTensor> {
                let rel = relative(&rotation_matrices(q)?, p, pairs, &std_over_scale)?;
                let rel_gt = relative(&rotation_matrices(&qg)?, &pg, pairs, &std_over_scale)?;
                ((rel - rel_gt)?.sqr()?.sum(D::Minus1)? + FROBENIUS_EPS)?
                    .sqrt()?
                    .mean_all()
            })()
            .map_err(ct)?;
            let wc = params.consistency_at(step);
            let loss = (|| -> candle_core::Result<CTensor> {
                let l = (&lt + (&lq * params.beta)?)?;
                l + (&lc * wc)?
            })()
            .map_err(ct)?;
            let scalar = |t: &CTensor| -> skyloc_nn::Result<f64> {
                Ok(f64::from(t.to_scalar::<f32>().map_err(ct)?))
            };
            Ok(StepOutput {
                metrics: BTreeMap::from([
                    ("l_t".to_owned(), scalar(&lt)?),
                    ("l_q".to_owned(), scalar(&lq)?),
                    ("l_c".to_owned(), scalar(&lc)?),
                    ("w_c".to_owned(), wc),
                ]),
                loss,
            })
        };
    let mut config = params.train.clone();
    config.context = skyloc_nn::train::context_digest(&(
        &params.head,
        params.head_seed,
        params.beta,
        params.consistency_weight,
        params.consistency_ramp,
        params.consistency_scale_m,
        params.neighbours,
        params.copies,
        params.variants,
        params.augment,
        params.half_turn,
        &data,
    ))?;
    let mut progress_plain = |r: &LogRecord| progress(r);
    let rep = train(
        &mut model,
        &config,
        run_dir,
        &mut step_fn,
        &mut progress_plain,
    )?;
    let head_trained = model.to_graph()?;
    let deploy = compose(&backbone, &head_trained)?;
    let onnx = run_dir.join(POSE_ONNX);
    skyloc_nn::onnx::write_onnx(&deploy, &onnx)?;
    let pj = serde_json::to_vec_pretty(params).map_err(Error::train)?;
    skyloc_core::fsutil::write_bytes_atomic(&run_dir.join(PARAMS_FILE), &pj)?;

    // Regression-only evaluation of the exported file.
    let reg = PoseRegressor::load(&onnx, &InferOptions::default())?;
    let mut results = Vec::new();
    for f in test_flights {
        let (_, test) = load_flight(f)?;
        results.extend(regression_rows(&reg, &test, "regression")?);
    }
    let train_subset: Vec<PoseSample> = samples
        .iter()
        .step_by((samples.len() / 200).max(1))
        .cloned()
        .collect();
    let mut tr = regression_rows(&reg, &train_subset, "regression")?;
    tr.retain(|r| r.condition == "day");
    for r in &mut tr {
        r.condition = "day (training frames)".into();
    }
    results.extend(tr);
    let report = TrainPoseReport {
        params: params.clone(),
        train_flights: train_flights
            .iter()
            .map(|p| p.display().to_string())
            .collect(),
        train_frames: samples.len(),
        train_views: bank.views.len(),
        head_parameters,
        feature_seconds,
        train_seconds: rep.seconds,
        final_loss: rep.final_loss,
        norm,
        results,
    };
    let rj = serde_json::to_vec_pretty(&report).map_err(Error::train)?;
    skyloc_core::fsutil::write_bytes_atomic(&run_dir.join(REPORT_FILE), &rj)?;
    note(&markdown(&report.results));
    Ok(report)
}

/// Regression-only rows (day, and night when every frame has one) of
/// `samples`.
pub fn regression_rows(
    reg: &PoseRegressor,
    samples: &[PoseSample],
    method: &str,
) -> Result<Vec<PoseRow>> {
    let gt: Vec<Pose> = samples.iter().map(|s| s.pose).collect();
    let mut rows = Vec::new();
    let day: Vec<PathBuf> = samples.iter().map(|s| s.image.clone()).collect();
    let night: Option<Vec<PathBuf>> = samples
        .iter()
        .map(|s| night_image(s).map(Path::to_path_buf))
        .collect();
    let mut sets = vec![("day", day)];
    if let Some(n) = night {
        sets.push(("night", n));
    }
    for (cond, paths) in sets {
        let inputs: Vec<Vec<f32>> = paths
            .par_iter()
            .map(|p| reg.input(&read_rgb(p)?))
            .collect::<Result<_>>()?;
        let est: Vec<Option<Pose>> = reg.run(&inputs)?.into_iter().map(Some).collect();
        rows.push(evaluate(method, cond, &gt, &est)?);
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_training_data_identity_follows_the_frames_not_their_folder() {
        let frame = |dir: &Path, name: &str, bytes: &[u8], z: f64| {
            let image = dir.join(format!("{name}.png"));
            std::fs::write(&image, bytes).unwrap();
            PoseSample {
                name: name.into(),
                image,
                variants: vec![
                    ("fog".into(), dir.join("missing-fog.png")),
                    (NIGHT.into(), dir.join("missing-night.png")),
                ],
                pose: Pose::from_rotation_and_center(
                    skyloc_core::pose::Quat::IDENTITY,
                    [1.0, 2.0, z],
                ),
                depth: None,
                prior: None,
            }
        };
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let id = |s: &[PoseSample]| training_data_identity(s, false).unwrap();
        let here = id(&[frame(a.path(), "f0", b"pixels", 100.0)]);
        // The same frame in another folder: the same identity.
        assert_eq!(here, id(&[frame(b.path(), "f0", b"pixels", 100.0)]));
        // Other pixels, another pose, another name: another identity.
        assert_ne!(here, id(&[frame(b.path(), "f0", b"pixelz", 100.0)]));
        assert_ne!(here, id(&[frame(b.path(), "f0", b"pixels", 100.5)]));
        assert_ne!(here, id(&[frame(b.path(), "f1", b"pixels", 100.0)]));
        // The night variant counts only when trained on (other kinds are
        // never read, so their missing files do not matter); a missing
        // night image is an error that names it.
        let err = training_data_identity(&[frame(a.path(), "f0", b"pixels", 100.0)], true)
            .unwrap_err()
            .to_string();
        assert!(err.contains("missing-night.png"), "{err}");
        let mut s = frame(a.path(), "f0", b"pixels", 100.0);
        std::fs::write(a.path().join("missing-night.png"), b"dark").unwrap();
        let with_night = training_data_identity(std::slice::from_ref(&s), true).unwrap();
        assert_ne!(with_night, here);
        assert_eq!(with_night[0].images[1].0, NIGHT);
        // The same bytes under another kind are not the night view.
        s.variants = vec![("fog".into(), a.path().join("missing-night.png"))];
        assert_eq!(training_data_identity(&[s], true).unwrap(), here);
    }

    #[test]
    fn rotation_matrices_match_the_core_quaternion() {
        let q = skyloc_core::pose::Quat::from_axis_angle([0.4, -0.3, 1.2]).unwrap();
        let t = CTensor::from_vec(
            q.to_array().map(|v| v as f32).to_vec(),
            (1, 4),
            &Device::Cpu,
        )
        .unwrap();
        let r = rotation_matrices(&t).unwrap().flatten_all().unwrap();
        let r: Vec<f32> = r.to_vec1().unwrap();
        let m = q.to_rotation_matrix();
        for i in 0..3 {
            for j in 0..3 {
                assert!((f64::from(r[i * 3 + j]) - m[i][j]).abs() < 1e-6);
            }
        }
    }

    #[test]
    fn relative_transform_is_frame_invariant_and_zero_for_equal_pairs() {
        // Two cameras and the same two moved by a common rigid motion give
        // the same relative transform.
        let dev = Device::Cpu;
        let qa = skyloc_core::pose::Quat::from_axis_angle([0.1, 0.2, 0.3]).unwrap();
        let qb = skyloc_core::pose::Quat::from_axis_angle([-0.2, 0.1, 0.5]).unwrap();
        let g = skyloc_core::pose::Quat::from_axis_angle([0.0, 0.0, 0.7]).unwrap();
        let ca = [1.0, 2.0, 3.0];
        let cb = [4.0, -1.0, 2.5];
        let moved = |c: [f64; 3]| g.rotate(c);
        // World moved by g: world-to-camera R' = R g^-1, C' = g C.
        let qa2 = qa.multiply(&g.inverse());
        let qb2 = qb.multiply(&g.inverse());
        let q = |v: &[skyloc_core::pose::Quat]| {
            CTensor::from_vec(
                v.iter()
                    .flat_map(|q| q.to_array().map(|x| x as f32))
                    .collect(),
                (v.len(), 4),
                &dev,
            )
            .unwrap()
        };
        let c = |v: &[[f64; 3]]| {
            CTensor::from_vec(
                v.iter().flat_map(|c| c.map(|x| x as f32)).collect(),
                (v.len(), 3),
                &dev,
            )
            .unwrap()
        };
        let one = CTensor::from_vec(vec![1.0f32; 3], (1, 3), &dev).unwrap();
        let a = relative(
            &rotation_matrices(&q(&[qa, qb])).unwrap(),
            &c(&[ca, cb]),
            1,
            &one,
        )
        .unwrap();
        let b = relative(
            &rotation_matrices(&q(&[qa2, qb2])).unwrap(),
            &c(&[moved(ca), moved(cb)]),
            1,
            &one,
        )
        .unwrap();
        let d: f32 = (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .max_all()
            .unwrap()
            .to_scalar()
            .unwrap();
        assert!(d < 1e-5, "{d}");
    }

    #[test]
    fn the_curriculum_ramps_and_bad_params_are_refused() {
        let p = TrainPoseParams::default();
        assert_eq!(p.consistency_at(0), 0.0);
        assert!((p.consistency_at(p.train.steps) - p.consistency_weight).abs() < 1e-12);
        assert!(p.consistency_at(p.train.steps / 4) < p.consistency_weight);
        let mut bad = p.clone();
        bad.train.batch_size = 7;
        assert!(bad.validate().is_err());
        let mut bad = p;
        bad.consistency_scale_m = 0.0;
        assert!(bad.validate().is_err());
    }
}

//! Training EffiVGG for drone -> satellite retrieval (`skyloc train
//! features`), and the retrieval evaluation of a model or a baseline.
//!
//! One step: the next batch of the [`ExclusiveSampler`] (epoch `e` = step /
//! batches per epoch, so a resumed run sees the same batches), drone frames
//! and their positive tiles through the multi-branch network in training
//! mode (two forward passes, BN batch statistics), the symmetric weighted
//! InfoNCE ([`weighted_info_nce`], `alpha = sigmoid(5 IoU)`, or plain with
//! `weighted = false`) with the learnable log-scale `theta` (a parameter
//! `loss.log_scale` of the training graph, dropped on export), AdamW with
//! warm-up + cosine (skyloc-nn's loop: checkpoints, resume, metrics).
//!
//! Augmentations (seeded per step): the tile rotated by a random multiple
//! of 90 degrees (drone headings are arbitrary), a horizontal flip shared
//! by the drone frame and its tile, and a brightness jitter of the drone
//! frame. Optionally ([`NightAugment`]) a share of the drone frames is
//! replaced by low-light renders of the same frame (the skyloc-sim sensor
//! model with randomised parameters, see [`crate::night`]), some of them
//! passed through the shipped enhancer first, so that the descriptor holds
//! for night queries with and without the enhancer in front.
//!
//! After training the graph is re-parameterised ([`reparameterize`]) and
//! both forms are exported: `effivgg.onnx` (deploy, fused) and
//! `effivgg-multibranch.onnx` (for the speed comparison). The evaluation
//! embeds the test queries and the whole gallery with the exported deploy
//! model (tract), writes `.npy` descriptors and name lists, and scores them
//! with [`skyloc_metrics::retrieval::evaluate_gta`] - the same code as
//! `skyloc eval retrieval`. Baselines: the same network untrained, and raw
//! pixels (a mean-free 16 x 16 thumbnail per image). Night rows: the same
//! test queries rendered with the `night` sensor preset (the one of the
//! flights' `night` variant), as captured and through the shipped enhancer.

use std::collections::BTreeMap;
use std::path::Path;

use candle_core::{Device, Tensor as CTensor};
use serde::{Deserialize, Serialize};
use skyloc_metrics::retrieval::io::write_npy_f32;
use skyloc_metrics::retrieval::{
    EngineOptions, GalleryLocations, GtaInputs, RetrievalConfig, RetrievalMetrics, RetrievalReport,
    RetrievalSource, evaluate_gta,
};
use skyloc_nn::infer::{InferOptions, Model};
use skyloc_nn::rng::SplitMix64;
use skyloc_nn::train::{CandleGraph, LogRecord, StepOutput, TrainConfig, train};
use skyloc_nn::{Graph, Tensor};

use crate::data::{ImageStack, RetrievalData, Split};
use crate::loss::{CldpParams, InfoNceParams, cldp, initial_log_scale, weighted_info_nce};
use crate::model::{EffiVggParams, IMAGENET_MEAN, IMAGENET_STD, build_train, reparameterize};
use crate::night::{NightAugment, Sensor, night_stack};
use crate::sampler::{ExclusiveSampler, SamplerParams, TrainPair};
use crate::{Error, Result};

/// The deploy (fused) model file of a run.
pub const DEPLOY_ONNX: &str = "effivgg.onnx";
/// The multi-branch model file of a run.
pub const MULTIBRANCH_ONNX: &str = "effivgg-multibranch.onnx";
/// The run's parameters.
pub const CONFIG_FILE: &str = "config.json";
/// The run's results.
pub const METRICS_FILE: &str = "metrics.json";
/// Folder of the evaluation files (descriptors, names, locations).
pub const EVAL_DIR: &str = "eval";
/// Name of the learnable log-scale parameter in the training graph.
pub const LOG_SCALE_PARAM: &str = "loss.log_scale";
/// Default input side.
pub const DEFAULT_SIZE: usize = 128;
/// Default steps.
pub const DEFAULT_STEPS: u64 = 600;
/// Default pairs per batch.
pub const DEFAULT_BATCH: usize = 24;
/// Default peak learning rate.
pub const DEFAULT_LR_MAX: f64 = 2e-3;
/// Default final learning rate.
pub const DEFAULT_LR_MIN: f64 = 2e-5;
/// Default warm-up steps.
pub const DEFAULT_WARMUP: u64 = 30;
/// Default gradient clip.
pub const DEFAULT_GRAD_CLIP: f64 = 5.0;
/// Brightness jitter range of the drone frame (multiplicative).
pub const BRIGHTNESS_RANGE: [f64; 2] = [0.75, 1.25];
pub use crate::embed::{EMBED_BATCH, THUMB_CELLS, embed_stack, thumbnail_descriptors};
/// Seed of the night renders of the test queries.
pub const NIGHT_EVAL_SEED: u64 = 0x006e_6967_6874;
/// Result row: the trained model on night renders of the test queries.
pub const NIGHT_ROW: &str = "EffiVGG trained, night queries";
/// Result row: the same night renders through the shipped enhancer.
pub const NIGHT_ENHANCED_ROW: &str = "EffiVGG trained, night queries + enhancer";

/// Everything that defines a features training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrainFeaturesParams {
    /// Architecture.
    pub net: EffiVggParams,
    /// Seed of the initial parameters.
    pub net_seed: u64,
    /// Input side (drone frames and tiles are centre-cropped squares).
    pub size: usize,
    /// Loop settings (`batch_size` = pairs per batch).
    pub train: TrainConfig,
    /// Weighted InfoNCE (`alpha = sigmoid(5 IoU)`); false: plain InfoNCE.
    pub weighted: bool,
    /// Rotation / flip / brightness augmentation.
    pub augment: bool,
    /// Low-light training frames (off by default).
    pub night: NightAugment,
    /// CLDP as a second loss term (off by default; not written to
    /// `config.json` when off, so earlier runs' configs stay the same).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cldp: Option<CldpTerm>,
    /// Threads of the rayon pool the run executes in (data loading and
    /// candle's CPU kernels; 0 = all cores).
    pub threads: usize,
}

impl Default for TrainFeaturesParams {
    fn default() -> Self {
        Self {
            net: EffiVggParams::default(),
            net_seed: 0,
            size: DEFAULT_SIZE,
            train: TrainConfig {
                steps: DEFAULT_STEPS,
                batch_size: DEFAULT_BATCH,
                lr_max: DEFAULT_LR_MAX,
                lr_min: DEFAULT_LR_MIN,
                warmup_steps: DEFAULT_WARMUP,
                grad_clip: Some(DEFAULT_GRAD_CLIP),
                checkpoint_every: 100,
                log_every: 10,
                ..TrainConfig::default()
            },
            weighted: true,
            augment: true,
            night: NightAugment::default(),
            cldp: None,
            threads: 2,
        }
    }
}

/// Default weight of the CLDP term next to the weighted InfoNCE.
pub const DEFAULT_CLDP_WEIGHT: f64 = 0.5;

/// CLDP (LumiLoc's contrastive learning with dynamic prototypes) as a
/// second term of the training loss: `loss = InfoNCE + weight * CLDP`, with
/// CLDP on the batch's drone and tile descriptors together (`[2B, D]`, so
/// that a frame and its tile tend to share a prototype), prototypes
/// re-clustered every step (seeded by the run seed's stream for the step) and capped
/// at the batch's `2B` descriptors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CldpTerm {
    /// Weight of the CLDP total.
    pub weight: f64,
    /// The loss settings: `prototypes` per step are capped at `2B`, and the
    /// k-means seed is set on every step.
    #[serde(flatten)]
    pub loss: CldpParams,
}

impl Default for CldpTerm {
    fn default() -> Self {
        Self {
            weight: DEFAULT_CLDP_WEIGHT,
            loss: CldpParams::default(),
        }
    }
}

impl CldpTerm {
    /// Errors unless the weight is finite and > 0, there are at least 2
    /// prototypes, the temperature is finite and > 0 and the margin and
    /// inner weights are finite and >= 0.
    pub fn validate(&self) -> Result<()> {
        let l = &self.loss;
        if !(self.weight.is_finite() && self.weight > 0.0) {
            return Err(Error::Param {
                name: "cldp.weight",
                reason: format!("{} must be finite and > 0", self.weight),
            });
        }
        if l.prototypes < 2 {
            return Err(Error::Param {
                name: "cldp.prototypes",
                reason: format!("{} prototypes; need at least 2", l.prototypes),
            });
        }
        if !(l.temperature.is_finite() && l.temperature > 0.0) {
            return Err(Error::Param {
                name: "cldp.temperature",
                reason: format!("{} must be finite and > 0", l.temperature),
            });
        }
        for (name, v) in [
            ("cldp.margin", l.margin),
            ("cldp.prototype_weight", l.prototype_weight),
            ("cldp.instance_weight", l.instance_weight),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::Param {
                    name,
                    reason: format!("{v} must be finite and >= 0"),
                });
            }
        }
        Ok(())
    }

    /// `weight * CLDP` of one step's drone and tile descriptors (`[B, D]`
    /// each, taken together), and the unweighted CLDP value; `None` when
    /// fewer than 2 prototypes fit.
    pub fn loss(
        &self,
        drone: &CTensor,
        tile: &CTensor,
        seed: u64,
    ) -> Result<Option<(CTensor, f64)>> {
        let both = CTensor::cat(&[drone, tile], 0).map_err(Error::train)?;
        let cp = self.params(both.dims().first().copied().unwrap_or(0), seed);
        if cp.prototypes < 2 {
            return Ok(None);
        }
        let c = cldp(&both, &cp)?;
        let value = c
            .total
            .to_dtype(candle_core::DType::F64)
            .and_then(|t| t.to_scalar::<f64>())
            .map_err(Error::train)?;
        let weighted = c.total.affine(self.weight, 0.0).map_err(Error::train)?;
        Ok(Some((weighted, value)))
    }

    /// The loss settings of one step with `features` descriptors.
    fn params(&self, features: usize, seed: u64) -> CldpParams {
        CldpParams {
            prototypes: self.loss.prototypes.min(features),
            seed,
            ..self.loss.clone()
        }
    }
}

/// One row of a results table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RetrievalRow {
    /// Method.
    pub method: String,
    /// Recall@1, percent.
    pub r1: f64,
    /// Recall@5, percent.
    pub r5: f64,
    /// Recall@10, percent.
    pub r10: f64,
    /// mAP (GTA-UAV / scikit-learn form), percent.
    pub ap: f64,
    /// SDM@3.
    pub sdm3: f64,
    /// Dis@1, metres.
    pub dis1: f64,
    /// Queries.
    pub queries: usize,
    /// Gallery size.
    pub gallery: usize,
}

/// The results of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainFeaturesReport {
    /// Steps run in this call.
    pub steps_run: u64,
    /// Step the run resumed from.
    pub resumed_from: Option<u64>,
    /// Loss of the last step.
    pub final_loss: f64,
    /// Seconds of training in this call.
    pub seconds: f64,
    /// Parameters of the multi-branch and the deploy graph.
    pub parameters: [usize; 2],
    /// Max |multi-branch - fused| descriptor difference on test images.
    pub reparam_max_abs_diff: f32,
    /// Training pairs and queries, test queries, gallery tiles.
    pub counts: BTreeMap<String, usize>,
    /// Cross-area test results: trained, untrained, raw pixels, and the
    /// trained model on night queries ([`NIGHT_ROW`],
    /// [`NIGHT_ENHANCED_ROW`]).
    pub results: Vec<RetrievalRow>,
}

/// A Markdown table of `rows`.
pub fn markdown(rows: &[RetrievalRow]) -> String {
    let mut s = String::from(
        "| method | R@1 | R@5 | R@10 | AP | SDM@3 | Dis@1 (m) |\n|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {:.2} | {:.2} | {:.2} | {:.2} | {:.4} | {:.1} |\n",
            r.method, r.r1, r.r5, r.r10, r.ap, r.sdm3, r.dis1
        ));
    }
    s
}

/// Per-sample augmentation.
#[derive(Debug, Clone, Copy)]
struct Aug {
    rot90: usize,
    flip: bool,
    brightness: f32,
}

impl Aug {
    const NONE: Aug = Aug {
        rot90: 0,
        flip: false,
        brightness: 1.0,
    };

    fn draw(rng: &mut SplitMix64) -> Aug {
        Aug {
            rot90: rng.below(4),
            flip: rng.uniform() < 0.5,
            brightness: (BRIGHTNESS_RANGE[0]
                + rng.uniform() * (BRIGHTNESS_RANGE[1] - BRIGHTNESS_RANGE[0]))
                as f32,
        }
    }
}

/// Copies image `src` (`[3, s, s]`) into `dst` with the rotation (by
/// `rot90` quarter turns), the flip and the brightness factor applied in
/// [0, 1] space (then re-normalised).
fn augment_into(dst: &mut [f32], src: &[f32], s: usize, aug: Aug, rotate: bool, bright: bool) {
    for c in 0..3 {
        let (m, sd) = (IMAGENET_MEAN[c], IMAGENET_STD[c]);
        for y in 0..s {
            for x in 0..s {
                let xf = if aug.flip { s - 1 - x } else { x };
                let (sx, sy) = match if rotate { aug.rot90 } else { 0 } {
                    1 => (y, s - 1 - xf),
                    2 => (s - 1 - xf, s - 1 - y),
                    3 => (s - 1 - y, xf),
                    _ => (xf, y),
                };
                let v = src[(c * s + sy) * s + sx];
                dst[(c * s + y) * s + x] = if bright && aug.brightness != 1.0 {
                    let raw = (v * sd + m) * aug.brightness;
                    (raw.clamp(0.0, 1.0) - m) / sd
                } else {
                    v
                };
            }
        }
    }
}

/// A batch `[len, 3, s, s]` of `images` (each `[3, s, s]`) with their
/// augmentations; tiles are rotated, drone frames get the brightness jitter.
fn batch_tensor(images: &[&[f32]], s: usize, augs: &[Aug], tile: bool) -> Result<CTensor> {
    let n = 3 * s * s;
    let mut data = vec![0.0f32; images.len() * n];
    for (k, (img, &a)) in images.iter().zip(augs).enumerate() {
        augment_into(&mut data[k * n..(k + 1) * n], img, s, a, tile, !tile);
    }
    CTensor::from_vec(data, (images.len(), 3, s, s), &Device::Cpu).map_err(Error::train)
}

/// The low-light renders of the training frames: raw, and (when the
/// enhanced share is positive) the same renders through the enhancer.
struct NightFrames {
    raw: ImageStack,
    enhanced: Option<ImageStack>,
    renders: usize,
}

impl NightFrames {
    fn load(
        night: &NightAugment,
        split: &Split,
        norm: &skyloc_nn::Normalisation,
    ) -> Result<Option<Self>> {
        if !night.active() {
            return Ok(None);
        }
        let size = split.images.size;
        let render = |enh: Option<&skyloc_enhance::Enhancer>| {
            night_stack(
                &split.paths,
                size,
                norm,
                night.renders,
                night.seed,
                Sensor::Random,
                enh,
            )
        };
        let raw = render(None)?;
        let enhanced = if night.enhanced_share > 0.0 {
            Some(render(Some(&builtin_enhancer()?))?)
        } else {
            None
        };
        Ok(Some(Self {
            raw,
            enhanced,
            renders: night.renders,
        }))
    }

    /// Draws the replacement of drone frame `q`: a render (raw or
    /// enhanced), or `None` for the day frame.
    fn draw<'a>(
        &'a self,
        night: &NightAugment,
        q: usize,
        rng: &mut SplitMix64,
    ) -> Option<&'a [f32]> {
        if rng.uniform() >= night.probability {
            return None;
        }
        let k = q * self.renders + rng.below(self.renders);
        match &self.enhanced {
            Some(e) if rng.uniform() < night.enhanced_share => Some(e.image(k)),
            _ => Some(self.raw.image(k)),
        }
    }
}

/// The shipped enhancer with its default settings (tract).
fn builtin_enhancer() -> Result<skyloc_enhance::Enhancer> {
    skyloc_enhance::Enhancer::builtin(
        &InferOptions::default(),
        skyloc_enhance::EnhanceParams::default(),
    )
    .map_err(|e| Error::Param {
        name: "enhancer",
        reason: e.to_string(),
    })
}

/// The training pairs (one per positive tile) and semi-positive links.
pub fn training_pairs(split: &Split) -> (Vec<TrainPair>, Vec<(usize, usize)>, Vec<f64>) {
    let mut pairs = Vec::new();
    let mut ious = Vec::new();
    let mut links = Vec::new();
    for (q, query) in split.queries.iter().enumerate() {
        for &(t, iou) in &query.positives {
            pairs.push(TrainPair { drone: q, tile: t });
            ious.push(iou);
        }
        links.extend(query.linked.iter().map(|&t| (q, t)));
    }
    (pairs, links, ious)
}

/// Scores query and gallery descriptors on `split` with skyloc-metrics
/// (files under `dir`: `{tag}-query.npy`, names, `gallery-*.npy`, the tile
/// locations CSV).
#[allow(clippy::too_many_arguments)]
pub fn score(
    method: &str,
    data: &RetrievalData,
    split: &Split,
    query: &[f32],
    gallery: &[f32],
    dim: usize,
    dir: &Path,
) -> Result<RetrievalRow> {
    let report = score_report(method, data, split, query, gallery, dim, dir)?;
    Ok(RetrievalRow::from_metrics(method, &report.all))
}

/// [`score`] with the whole skyloc-metrics report (Recall@K for every K,
/// accuracy vs distance, conventions).
#[allow(clippy::too_many_arguments)]
pub fn score_report(
    method: &str,
    data: &RetrievalData,
    split: &Split,
    query: &[f32],
    gallery: &[f32],
    dim: usize,
    dir: &Path,
) -> Result<RetrievalReport> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let tag: String = method
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect();
    let write_names = |path: &Path, names: &mut dyn Iterator<Item = &str>| -> Result<()> {
        let mut text = String::new();
        for n in names {
            text.push_str(n);
            text.push('\n');
        }
        Ok(skyloc_core::fsutil::write_bytes_atomic(
            path,
            text.as_bytes(),
        )?)
    };
    let qn = dir.join(format!("{tag}-query.txt"));
    let gn = dir.join("gallery.txt");
    let loc = dir.join("gallery-locations.csv");
    write_names(&qn, &mut split.queries.iter().map(|q| q.name.as_str()))?;
    write_names(&gn, &mut data.tiles.iter().map(String::as_str))?;
    let mut csv = String::from("name,x,y\n");
    for (n, l) in data.tiles.iter().zip(&data.tile_locations) {
        csv.push_str(&format!("{n},{},{}\n", l[0], l[1]));
    }
    skyloc_core::fsutil::write_bytes_atomic(&loc, csv.as_bytes())?;
    let qf = dir.join(format!("{tag}-query.npy"));
    let gf = dir.join(format!("{tag}-gallery.npy"));
    write_npy_f32(&qf, split.queries.len(), dim, query)?;
    write_npy_f32(&gf, data.tiles.len(), dim, gallery)?;
    Ok(evaluate_gta(
        &GtaInputs {
            pairs_json: split.pairs_json.clone(),
            gallery_names: gn,
            source: RetrievalSource::Descriptors {
                query_npy: qf,
                query_names: qn,
                gallery_npy: gf,
                normalize: false,
            },
            gallery_locations: GalleryLocations::Csv(loc),
            altitude_edges: Vec::new(),
            distance: skyloc_metrics::retrieval::task::DistanceKind::Planar,
        },
        &RetrievalConfig::default(),
        &EngineOptions::default(),
    )?)
}

impl RetrievalRow {
    /// The table row of `m` (MMGEO table 2 columns; NaN where the metrics
    /// lack a value, e.g. SDM without locations).
    pub fn from_metrics(method: &str, m: &RetrievalMetrics) -> Self {
        let at = |v: &[skyloc_metrics::retrieval::AtK], k: usize| {
            v.iter().find(|a| a.k == k).map_or(f64::NAN, |a| a.value)
        };
        let (sdm3, dis1) = m
            .spatial
            .as_ref()
            .map_or((f64::NAN, f64::NAN), |s| (at(&s.sdm, 3), at(&s.dis, 1)));
        Self {
            method: method.to_owned(),
            r1: at(&m.recall, 1),
            r5: at(&m.recall, 5),
            r10: at(&m.recall, 10),
            ap: m.ap_sklearn,
            sdm3,
            dis1,
            queries: m.queries,
            gallery: m.gallery,
        }
    }
}

/// Embeds `split`'s queries and the gallery with the ONNX model at `onnx`
/// (tract) and scores them.
pub fn evaluate_model(
    method: &str,
    onnx: &Path,
    data: &RetrievalData,
    split: &Split,
    dir: &Path,
) -> Result<RetrievalRow> {
    let model = Model::load(onnx, &InferOptions::default())?;
    let (q, dim) = embed_stack(&model, &split.images)?;
    let (g, _) = embed_stack(&model, &data.tile_images)?;
    score(method, data, split, &q, &g, dim, dir)
}

/// The deploy model of a run folder and the input side of its
/// `config.json`.
pub fn load_run_model(run_dir: &Path, opts: &InferOptions) -> Result<(Model, usize)> {
    let (model, size, _) = load_run_model_bytes(run_dir, opts)?;
    Ok((model, size))
}

/// [`load_run_model`], with the ONNX bytes the model was loaded from (one
/// read, so that a digest of them describes the loaded model).
pub fn load_run_model_bytes(
    run_dir: &Path,
    opts: &InferOptions,
) -> Result<(Model, usize, Vec<u8>)> {
    let config_path = run_dir.join(CONFIG_FILE);
    let text = skyloc_core::fsutil::read_regular_to_string(&config_path)
        .map_err(|e| Error::io(&config_path, e))?;
    let params: TrainFeaturesParams = serde_json::from_str(&text).map_err(|e| Error::Param {
        name: "features run",
        reason: format!("{}: {e}", config_path.display()),
    })?;
    let path = run_dir.join(DEPLOY_ONNX);
    let bytes = skyloc_core::fsutil::read_regular(&path).map_err(|e| Error::io(&path, e))?;
    let model = Model::from_bytes(&bytes, &path.display().to_string(), opts)?;
    Ok((model, params.size, bytes))
}

fn remove_log_scale(mut g: Graph) -> Graph {
    g.params.remove(LOG_SCALE_PARAM);
    g
}

/// The training graph: EffiVGG plus the `loss.log_scale` parameter.
pub fn training_graph(params: &TrainFeaturesParams) -> Result<Graph> {
    let mut g = build_train(&params.net, params.net_seed)?;
    g.params.insert(
        LOG_SCALE_PARAM.to_owned(),
        Tensor::new(vec![1], vec![initial_log_scale() as f32])?,
    );
    g.contract.extra["trained_by"] = serde_json::json!("skyloc train features");
    Ok(g)
}

/// Trains on the dataset at `dataset`; writes the models, `config.json` and
/// `metrics.json` into `run_dir` (plus the checkpoint, `metrics.jsonl` and
/// the evaluation files). Resumes a run of the same configuration.
pub fn train_features(
    params: &TrainFeaturesParams,
    dataset: &Path,
    run_dir: &Path,
    progress: &mut (dyn FnMut(&LogRecord) + Send),
) -> Result<TrainFeaturesReport> {
    params.net.validate()?;
    if !params.size.is_multiple_of(params.net.input_multiple) {
        return Err(Error::Param {
            name: "size",
            reason: format!(
                "{} must be a multiple of {}",
                params.size, params.net.input_multiple
            ),
        });
    }
    std::fs::create_dir_all(run_dir).map_err(|e| Error::io(run_dir, e))?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(params.threads)
        .build()
        .map_err(|e| Error::Param {
            name: "threads",
            reason: e.to_string(),
        })?;
    pool.install(|| run(params, dataset, run_dir, progress))
}

fn run(
    params: &TrainFeaturesParams,
    dataset: &Path,
    run_dir: &Path,
    progress: &mut (dyn FnMut(&LogRecord) + Send),
) -> Result<TrainFeaturesReport> {
    let norm = params
        .net
        .contract()
        .input_normalisation()
        .cloned()
        .ok_or_else(|| Error::Param {
            name: "net",
            reason: "the contract has no normalisation".into(),
        })?;
    params.night.validate()?;
    if let Some(c) = &params.cldp {
        c.validate()?;
    }
    let data = RetrievalData::load(dataset, params.size, &norm)?;
    let night = NightFrames::load(&params.night, &data.train, &norm)?;
    let (pairs, links, ious) = training_pairs(&data.train);
    if pairs.len() < 2 {
        return Err(Error::Param {
            name: "dataset",
            reason: format!(
                "{}: {} training pairs; need at least 2",
                data.train.pairs_json.display(),
                pairs.len()
            ),
        });
    }
    let sampler = ExclusiveSampler::new(
        pairs.clone(),
        &links,
        SamplerParams {
            batch_size: params.train.batch_size,
            min_batch: 2,
            seed: params.train.seed,
        },
    )?;
    let graph = training_graph(params)?;
    let parameters_train = graph.param_count() - 1;
    let mut model = CandleGraph::new(&graph)?;
    let info = InfoNceParams::default();
    let mut plan: Option<(u64, Vec<Vec<usize>>)> = None;
    // Epoch `e` covers steps `[e * per_epoch, (e + 1) * per_epoch)`; an
    // epoch whose plan has fewer batches wraps around within it.
    let per_epoch = sampler.epoch(0).batches.len().max(1) as u64;
    let mut step_fn = |g: &CandleGraph,
                       step: u64,
                       rng: &mut SplitMix64|
     -> skyloc_nn::Result<StepOutput> {
        let nn = |e: Error| skyloc_nn::Error::Train(e.to_string());
        let epoch = step / per_epoch;
        if plan.as_ref().is_none_or(|(e, _)| *e != epoch) {
            plan = Some((epoch, sampler.epoch(epoch).batches));
        }
        let batches = plan.as_ref().map_or(&[][..], |(_, b)| b.as_slice());
        let Some(batch) = batches.get((step % per_epoch) as usize % batches.len().max(1)) else {
            return Err(skyloc_nn::Error::Train(
                "the sampler produced no batch".into(),
            ));
        };
        let augs: Vec<Aug> = batch
            .iter()
            .map(|_| {
                if params.augment {
                    Aug::draw(rng)
                } else {
                    Aug::NONE
                }
            })
            .collect();
        let drones: Vec<&[f32]> = batch
            .iter()
            .map(|&p| {
                let q = pairs[p].drone;
                night
                    .as_ref()
                    .and_then(|n| n.draw(&params.night, q, rng))
                    .unwrap_or_else(|| data.train.images.image(q))
            })
            .collect();
        let tiles: Vec<&[f32]> = batch
            .iter()
            .map(|&p| data.tile_images.image(pairs[p].tile))
            .collect();
        let s = params.size;
        let xd = batch_tensor(&drones, s, &augs, false).map_err(nn)?;
        let xt = batch_tensor(&tiles, s, &augs, true).map_err(nn)?;
        let d = g.forward(&[xd], true)?.swap_remove(0);
        let t = g.forward(&[xt], true)?.swap_remove(0);
        let iou = if params.weighted {
            let v: Vec<f32> = batch.iter().map(|&p| ious[p] as f32).collect();
            Some(CTensor::from_vec(v, batch.len(), &Device::Cpu).map_err(skyloc_nn::Error::train)?)
        } else {
            None
        };
        let theta = g.parameter(LOG_SCALE_PARAM)?;
        let mut loss = weighted_info_nce(&d, &t, iou.as_ref(), theta, &info).map_err(nn)?;
        let mut extra = Vec::new();
        if let Some(term) = &params.cldp
            && let Some((weighted, value)) = term
                .loss(
                    &d,
                    &t,
                    SplitMix64::stream(params.train.seed, step).next_u64(),
                )
                .map_err(nn)?
        {
            extra.push(("cldp".to_owned(), value));
            loss = (loss + weighted).map_err(skyloc_nn::Error::train)?;
        }
        let temperature = (-f64::from(
            theta
                .flatten_all()
                .and_then(|t| t.to_vec1::<f32>())
                .map_err(skyloc_nn::Error::train)?
                .first()
                .copied()
                .unwrap_or(0.0),
        ))
        .exp();
        Ok(StepOutput {
            loss,
            metrics: BTreeMap::from([
                ("temperature".to_owned(), temperature),
                ("batch".to_owned(), batch.len() as f64),
            ])
            .into_iter()
            .chain(extra)
            .collect(),
        })
    };
    let mut progress_plain = |r: &LogRecord| progress(r);
    // The checkpoint also belongs to the network, input and loss settings.
    let mut config = params.train.clone();
    // (CLDP joins the digest only when on, so that earlier checkpoints
    // still resume.)
    let base = (
        &params.net,
        params.net_seed,
        params.size,
        params.weighted,
        params.augment,
        &params.night,
    );
    config.context = match &params.cldp {
        None => skyloc_nn::train::context_digest(&base)?,
        Some(c) => skyloc_nn::train::context_digest(&(base, c))?,
    };
    let report = train(
        &mut model,
        &config,
        run_dir,
        &mut step_fn,
        &mut progress_plain,
    )?;
    let trained = remove_log_scale(model.to_graph()?);
    let deploy = reparameterize(&trained, &params.net)?;
    let deploy_path = run_dir.join(DEPLOY_ONNX);
    let multi_path = run_dir.join(MULTIBRANCH_ONNX);
    skyloc_nn::onnx::write_onnx(&deploy, &deploy_path)?;
    skyloc_nn::onnx::write_onnx(&trained, &multi_path)?;
    let config = serde_json::to_vec_pretty(params).map_err(Error::train)?;
    skyloc_core::fsutil::write_bytes_atomic(&run_dir.join(CONFIG_FILE), &config)?;
    // Equivalence on real inputs: both exported files through tract.
    let sample = ImageStack {
        size: data.test.images.size,
        len: data.test.images.len.min(EMBED_BATCH),
        data: data.test.images.data
            [..data.test.images.len.min(EMBED_BATCH) * data.test.images.stride()]
            .to_vec(),
    };
    let fused = embed_stack(
        &Model::load(&deploy_path, &InferOptions::default())?,
        &sample,
    )?
    .0;
    let multi = embed_stack(
        &Model::load(&multi_path, &InferOptions::default())?,
        &sample,
    )?
    .0;
    let reparam_max_abs_diff = fused
        .iter()
        .zip(&multi)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    // Results on the cross-area test split.
    let eval_dir = run_dir.join(EVAL_DIR);
    let mut results = vec![evaluate_model(
        "EffiVGG trained",
        &deploy_path,
        &data,
        &data.test,
        &eval_dir,
    )?];
    let untrained_path = eval_dir.join("effivgg-untrained.onnx");
    let untrained = reparameterize(&build_train(&params.net, params.net_seed)?, &params.net)?;
    std::fs::create_dir_all(&eval_dir).map_err(|e| Error::io(&eval_dir, e))?;
    skyloc_nn::onnx::write_onnx(&untrained, &untrained_path)?;
    results.push(evaluate_model(
        "EffiVGG untrained",
        &untrained_path,
        &data,
        &data.test,
        &eval_dir,
    )?);
    let (q, dim) = thumbnail_descriptors(&data.test.images);
    let (g, _) = thumbnail_descriptors(&data.tile_images);
    results.push(score(
        "raw pixels 16x16",
        &data,
        &data.test,
        &q,
        &g,
        dim,
        &eval_dir,
    )?);
    // The trained model on night renders of the test queries, raw and
    // enhanced (the gallery stays the day-time tiles).
    let deploy_model = Model::load(&deploy_path, &InferOptions::default())?;
    let (gallery, gdim) = embed_stack(&deploy_model, &data.tile_images)?;
    let enhancer = builtin_enhancer()?;
    for (method, enh) in [(NIGHT_ROW, None), (NIGHT_ENHANCED_ROW, Some(&enhancer))] {
        let images = night_stack(
            &data.test.paths,
            params.size,
            &norm,
            1,
            NIGHT_EVAL_SEED,
            Sensor::Preset(skyloc_sim::degrade::LowLightParams::night()),
            enh,
        )?;
        let (q, _) = embed_stack(&deploy_model, &images)?;
        let split = Split {
            images,
            ..data.test.clone()
        };
        let dir = eval_dir.join(if enh.is_some() {
            "night-enhanced"
        } else {
            "night"
        });
        results.push(score(method, &data, &split, &q, &gallery, gdim, &dir)?);
    }
    let counts = BTreeMap::from([
        ("train_pairs".to_owned(), pairs.len()),
        ("train_queries".to_owned(), data.train.queries.len()),
        ("test_queries".to_owned(), data.test.queries.len()),
        ("gallery_tiles".to_owned(), data.tiles.len()),
        ("batches_per_epoch".to_owned(), per_epoch as usize),
    ]);
    let out = TrainFeaturesReport {
        steps_run: report.steps_run,
        resumed_from: report.resumed_from,
        final_loss: report.final_loss,
        seconds: report.seconds,
        parameters: [parameters_train, deploy.param_count()],
        reparam_max_abs_diff,
        counts,
        results,
    };
    let metrics = serde_json::to_vec_pretty(&out).map_err(Error::train)?;
    skyloc_core::fsutil::write_bytes_atomic(&run_dir.join(METRICS_FILE), &metrics)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stack(size: usize, len: usize, seed: u64) -> ImageStack {
        let mut rng = SplitMix64::new(seed);
        ImageStack {
            size,
            len,
            data: (0..len * 3 * size * size)
                .map(|_| rng.uniform() as f32 - 0.5)
                .collect(),
        }
    }

    #[test]
    fn augmentations_are_exact_permutations() {
        let s = 8;
        let src = stack(s, 1, 3);
        let mut out = vec![0.0; 3 * s * s];
        let four = Aug {
            rot90: 1,
            flip: false,
            brightness: 1.0,
        };
        // Four quarter turns give the identity.
        let mut cur = src.data.clone();
        for _ in 0..4 {
            augment_into(&mut out, &cur, s, four, true, false);
            cur.clone_from(&out);
        }
        assert_eq!(cur, src.data);
        // A quarter turn moves the top-left pixel to the top-right (or
        // bottom-left): a permutation, so the sorted values agree.
        augment_into(&mut out, &src.data, s, four, true, false);
        let (mut a, mut b) = (out.clone(), src.data.clone());
        a.sort_by(f32::total_cmp);
        b.sort_by(f32::total_cmp);
        assert_eq!(a, b);
        assert_ne!(out, src.data);
        // Flip twice = identity; brightness 1 changes nothing.
        let flip = Aug {
            rot90: 0,
            flip: true,
            brightness: 1.0,
        };
        augment_into(&mut out, &src.data, s, flip, false, true);
        let mut back = vec![0.0; out.len()];
        augment_into(&mut back, &out, s, flip, false, true);
        assert_eq!(back, src.data);
        // Brightness > 1 raises the raw values.
        let bright = Aug {
            rot90: 0,
            flip: false,
            brightness: 1.2,
        };
        augment_into(&mut out, &src.data, s, bright, false, true);
        let raw = |v: f32| v * IMAGENET_STD[0] + IMAGENET_MEAN[0];
        assert!(raw(out[0]) >= raw(src.data[0]) - 1e-6);
    }

    #[test]
    fn night_frames_replace_with_the_given_probability_and_share() {
        let frames = NightFrames {
            raw: stack(2, 6, 1),
            enhanced: Some(stack(2, 6, 2)),
            renders: 2,
        };
        let mut night = NightAugment {
            probability: 0.0,
            enhanced_share: 0.5,
            ..NightAugment::default()
        };
        // Probability 0: never replaced (one draw per call).
        let mut rng = SplitMix64::new(9);
        assert!((0..100).all(|_| frames.draw(&night, 1, &mut rng).is_none()));
        // Probability 1: always one of frame q's renders, raw or enhanced,
        // in about the given share.
        night.probability = 1.0;
        let (mut enhanced, n) = (0, 2000);
        for i in 0..n {
            let q = i % 3;
            let img = frames.draw(&night, q, &mut rng).unwrap();
            let find = |s: &ImageStack| (0..s.len).find(|&k| s.image(k) == img);
            match (find(&frames.raw), find(frames.enhanced.as_ref().unwrap())) {
                (Some(k), None) => assert_eq!(k / 2, q),
                (None, Some(k)) => {
                    assert_eq!(k / 2, q);
                    enhanced += 1;
                }
                other => panic!("{other:?}"),
            }
        }
        let share = f64::from(enhanced) / n as f64;
        assert!((share - 0.5).abs() < 0.05, "{share}");
        // Without an enhanced stack every replacement is raw.
        let raw_only = NightFrames {
            enhanced: None,
            ..frames
        };
        let img = raw_only.draw(&night, 0, &mut rng).unwrap();
        assert!(img == raw_only.raw.image(0) || img == raw_only.raw.image(1));
    }

    /// Gallery size of the planted test (the metrics need top-5 lists).
    const TINY_GALLERY: usize = 6;

    fn tiny_data(dir: &Path) -> RetrievalData {
        use crate::data::Query;
        let json = dir.join("test.json");
        let rec = |name: &str, pos: &str, x: f64| {
            serde_json::json!({
                "drone_img_name": name,
                "drone_loc_x_y": [x, 0.0],
                "pair_pos_sate_img_list": [pos],
                "pair_pos_semipos_sate_img_list": [pos],
            })
        };
        let recs =
            serde_json::json!([rec("q0.png", "t1.png", 10.0), rec("q1.png", "t2.png", 20.0)]);
        std::fs::write(&json, recs.to_string()).unwrap();
        let empty = || ImageStack {
            size: 1,
            len: 0,
            data: Vec::new(),
        };
        let query = |name: &str, t: usize| Query {
            name: name.into(),
            positives: vec![(t, 0.5)],
            linked: vec![t],
        };
        let split = Split {
            pairs_json: json,
            queries: vec![query("q0.png", 1), query("q1.png", 2)],
            images: empty(),
            paths: Vec::new(),
        };
        RetrievalData {
            root: dir.to_path_buf(),
            tiles: (0..TINY_GALLERY).map(|i| format!("t{i}.png")).collect(),
            tile_locations: (0..TINY_GALLERY).map(|i| [10.0 * i as f64, 0.0]).collect(),
            tile_images: empty(),
            train: split.clone(),
            test: split,
        }
    }

    #[test]
    fn scoring_goes_through_skyloc_metrics_with_known_ranks() {
        let dir = tempfile::tempdir().unwrap();
        let data = tiny_data(dir.path());
        // Gallery: tile i = e_i. q0 = e1 (its positive first); q1 is
        // closest to t0, then t2 (its positive second).
        let n = TINY_GALLERY;
        let mut g = vec![0.0f32; n * n];
        for i in 0..n {
            g[i * n + i] = 1.0;
        }
        let mut q = vec![0.0f32; 2 * n];
        q[1] = 1.0;
        q[n] = 0.8;
        q[n + 2] = 0.6;
        let r = score(
            "planted",
            &data,
            &data.test,
            &q,
            &g,
            n,
            &dir.path().join("e"),
        )
        .unwrap();
        assert_eq!((r.queries, r.gallery), (2, n));
        assert!((r.r1 - 50.0).abs() < 1e-9, "{r:?}");
        assert!((r.r5 - 100.0).abs() < 1e-9, "{r:?}");
        // AP: q0 = 1, q1 = 1/2 -> 75 %.
        assert!((r.ap - 75.0).abs() < 1e-9, "{r:?}");
        // Dis@1: q0's top-1 is at its location (0 m), q1's (t0) 20 m away.
        assert!((r.dis1 - 10.0).abs() < 1e-9, "{r:?}");
        let (pairs, links, ious) = training_pairs(&data.train);
        assert_eq!(pairs.len(), 2);
        assert_eq!(links, vec![(0, 1), (1, 2)]);
        assert_eq!(ious, vec![0.5, 0.5]);
        // A descriptor of another dimension is an error, not a panic.
        assert!(score("bad", &data, &data.test, &q[..4], &g, 2, dir.path()).is_err());
        assert!(score("bad", &data, &data.test, &q, &g[..n], n, dir.path()).is_err());
    }

    #[test]
    fn a_folder_without_tiles_json_names_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let norm = EffiVggParams::default().contract().inputs[0]
            .normalisation
            .clone()
            .unwrap();
        let e = RetrievalData::load(dir.path(), 32, &norm).unwrap_err();
        assert!(e.to_string().contains("tiles.json"), "{e}");
    }

    #[test]
    fn cldp_term_is_weighted_cldp_of_drones_and_tiles_together() {
        let mut rng = SplitMix64::new(3);
        let mut unit = |n: usize| -> CTensor {
            let d = 8;
            let mut v: Vec<f32> = (0..n * d).map(|_| rng.uniform() as f32 - 0.5).collect();
            for row in v.chunks_mut(d) {
                let norm = row.iter().map(|x| x * x).sum::<f32>().sqrt();
                row.iter_mut().for_each(|x| *x /= norm);
            }
            CTensor::from_vec(v, (n, d), &Device::Cpu).unwrap()
        };
        let (d, t) = (unit(3), unit(3));
        let term = CldpTerm {
            weight: 0.25,
            loss: CldpParams {
                prototypes: 50,
                ..CldpParams::default()
            },
        };
        let (weighted, value) = term.loss(&d, &t, 9).unwrap().unwrap();
        // Prototypes capped at the 6 descriptors; the same as cldp() on the
        // concatenation with those settings.
        let both = CTensor::cat(&[&d, &t], 0).unwrap();
        let direct = cldp(&both, &term.params(6, 9)).unwrap();
        assert_eq!(direct.prototypes.len(), 6);
        let direct_v = f64::from(direct.total.to_scalar::<f32>().unwrap());
        assert!(
            (value - direct_v).abs() < 1e-6 && value.is_finite(),
            "{value} {direct_v}"
        );
        let w = f64::from(weighted.to_scalar::<f32>().unwrap());
        assert!((w - 0.25 * value).abs() < 1e-6, "{w} {value}");
        // One descriptor each: 2 prototypes still fit; validation refuses
        // a non-positive weight and fewer than 2 prototypes.
        assert!(term.loss(&unit(1), &unit(1), 1).unwrap().is_some());
        assert!(
            CldpTerm {
                weight: 0.0,
                ..CldpTerm::default()
            }
            .validate()
            .is_err()
        );
        let refused = |change: fn(&mut CldpParams)| {
            let mut t = CldpTerm::default();
            change(&mut t.loss);
            t.validate().is_err()
        };
        assert!(refused(|l| l.prototypes = 1));
        assert!(refused(|l| l.temperature = 0.0));
        assert!(refused(|l| l.margin = f64::NAN));
        assert!(CldpTerm::default().validate().is_ok());
        // config.json: the loss settings flattened beside the weight, no
        // seed (set per step); a round trip keeps everything else.
        let text = serde_json::to_string(&term).unwrap();
        assert_eq!(
            text,
            r#"{"weight":0.25,"prototypes":50,"kmeans_iters":5,"margin":0.5,"temperature":0.1,"prototype_weight":1.0,"instance_weight":1.0}"#
        );
        let back: CldpTerm = serde_json::from_str(&text).unwrap();
        assert_eq!(back, term);
    }

    #[test]
    fn thumbnails_are_unit_and_mean_free() {
        let st = stack(32, 3, 5);
        let (d, dim) = thumbnail_descriptors(&st);
        assert_eq!(dim, 3 * THUMB_CELLS * THUMB_CELLS);
        for row in d.chunks(dim) {
            let n: f64 = row.iter().map(|v| f64::from(*v).powi(2)).sum();
            let m: f64 = row.iter().map(|v| f64::from(*v)).sum();
            assert!((n - 1.0).abs() < 1e-5 && m.abs() < 1e-4);
        }
        // A cell mean computed by hand: channel 0, cell (0, 0) of image 0.
        let cell = 32 / THUMB_CELLS;
        let mut sum = 0.0f64;
        for y in 0..cell {
            for x in 0..cell {
                sum += f64::from(st.image(0)[y * 32 + x]);
            }
        }
        let img = st.image(0);
        let mut v = vec![0.0f64; dim];
        for c in 0..3 {
            for y in 0..32 {
                for x in 0..32 {
                    v[(c * THUMB_CELLS + y / cell) * THUMB_CELLS + x / cell] +=
                        f64::from(img[(c * 32 + y) * 32 + x]);
                }
            }
        }
        assert!((v[0] - sum).abs() < 1e-9);
    }
}

//! `skyloc localize`: poses of drone frames against a map (dataset tiles +
//! map cloud): enhance -> retrieve -> regress -> ICP refine
//! (`skyloc_pose::localize`). Writes `name qw qx qy qz tx ty tz` lines
//! (world-to-camera; localised frames only) and a JSON report beside them
//! (per-frame confidence, reason, best tile, ICP). With a flight folder as
//! input, its ground truth gives the evaluation table. `--plots DIR` adds
//! the trajectory over the map, the confidence and the errors as pictures
//! (`localize_plots`).

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::Args;
use serde_json::json;
use skyloc_core::pose::{Pose, Quat};
use skyloc_enhance::{EnhanceParams, Enhancer};
use skyloc_io::flight::{Flight, PoseRecord};
use skyloc_metrics::pose::PoseFileKind;
use skyloc_pose::data::{load_flight, read_rgb};
use skyloc_pose::eval::{evaluate, markdown};
use skyloc_pose::fine::MatchMap;
use skyloc_pose::localize::{
    DEFAULT_LOW_LIGHT_LUMINANCE, EnhanceMode, FrameInput, LocalizeParams, Localizer, MapIndex,
    dsm_cloud,
};
use skyloc_pose::regress::PoseRegressor;

use skyloc_pose::resume::{Checkpoint, Done};
use skyloc_pose::views::ViewIndex;

use crate::BadInput;

/// Arguments of `skyloc localize`.
#[derive(Debug, Clone, Args)]
pub struct LocalizeArgs {
    /// A flight folder (flight.json: images, depth, intrinsics, ground
    /// truth) or images / folders of images.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// The map: a dataset folder from `skyloc dataset build` (tiles.json,
    /// satellite/).
    #[arg(long)]
    pub map: PathBuf,
    /// DSM GeoTIFF(s) of the map, for the ICP map cloud.
    #[arg(long)]
    pub dsm: Vec<PathBuf>,
    /// Take the DSM from this flight folder's map (flight.json `map.dsm`).
    #[arg(long)]
    pub dsm_from: Option<PathBuf>,
    /// Use every n-th DSM cell for the map cloud.
    #[arg(long, default_value_t = 4)]
    pub dsm_step: usize,
    /// Pose model (default: the shipped one).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Retrieve (tiles and rendered views) with a `skyloc train features`
    /// run (its effivgg.onnx and config.json) instead of the shipped
    /// EffiVGG, e.g. one trained on this map; the views must have been
    /// embedded with it (`skyloc train views --features-run`). The pose
    /// model keeps its own backbone.
    #[arg(long, value_name = "DIR")]
    pub features_run: Option<PathBuf>,
    /// Localise this variant of a flight's frames (e.g. `night`).
    #[arg(long)]
    pub variant: Option<String>,
    /// Output pose file; the report goes to the same path with `.json`.
    #[arg(short, long)]
    pub out: PathBuf,
    /// No enhancement.
    #[arg(long)]
    pub no_enhance: bool,
    /// No retrieval.
    #[arg(long)]
    pub no_retrieval: bool,
    /// Rendered-view database (views.json + views.npy, `skyloc train
    /// views`; default: the one beside `--model`, else the shipped one).
    #[arg(long)]
    pub views: Option<PathBuf>,
    /// No rendered-view database: the position comes from the regression
    /// (moved into the nearest retrieved tile) or the best tile.
    #[arg(long)]
    pub no_views: bool,
    /// No regression (the retrieval-only baseline).
    #[arg(long)]
    pub no_regression: bool,
    /// No ICP refinement.
    #[arg(long)]
    pub no_icp: bool,
    /// No camera-only fine stage (keypoint matching to the ortho + PnP).
    #[arg(long)]
    pub no_match: bool,
    /// Ortho GeoTIFF tile(s) of the map for the matching stage (default:
    /// the input flight's `map.ortho`, else the `--dsm-from` flight's).
    /// Matching also needs the map's DSM: `--dsm`, `--dsm-from`, or the
    /// input flight's `map.dsm`.
    #[arg(long)]
    pub ortho: Vec<PathBuf>,
    /// Each frame's prior (flight.json `prior`, e.g. dead reckoning after
    /// GNSS loss) is within this many metres of the truth: the matching
    /// stage searches the map inside this radius.
    #[arg(long, value_name = "METRES")]
    pub prior_radius: Option<f64>,
    /// Each frame's prior from a pose file (`name qw qx qy qz tx ty tz`,
    /// world-to-camera: a dead-reckoning log, or `skyloc sim priors`)
    /// instead of flight.json's; every frame needs a line.
    #[arg(long, value_name = "POSES")]
    pub priors: Option<PathBuf>,
    /// A keypoint network (ONNX, the `keypoints` contract of
    /// docs/MATCH.md) for the matching stage instead of SIFT, on the map
    /// and the frames.
    #[arg(long, value_name = "MODEL.onnx")]
    pub keypoint_model: Option<PathBuf>,
    /// Most map windows the matching stage tries per frame (the prior,
    /// the coarse estimate, then the retrieved tiles).
    #[arg(long, default_value_t = skyloc_pose::fine::FineParams::default().max_candidates)]
    pub match_candidates: usize,
    /// Start from each flight frame's prior pose (noisy GNSS/IMU) and refine
    /// it with ICP only.
    #[arg(long)]
    pub from_prior: bool,
    /// Keep the regressed position even outside every retrieved tile.
    #[arg(long)]
    pub no_snap: bool,
    /// Headings ICP tries from an image-based start (1: the coarse one).
    /// This and the other ICP flags set the image-based start's ICP; a
    /// start from the prior uses 30/10/3 m passes, a 40 m trust region and
    /// its own heading.
    #[arg(long, default_value_t = skyloc_pose::localize::IcpRefineParams::default().yaw_hypotheses)]
    pub icp_headings: usize,
    /// Headings that go on past ICP's first pass (the best by fitness).
    #[arg(long, default_value_t = skyloc_pose::localize::IcpRefineParams::default().heading_survivors)]
    pub icp_survivors: usize,
    /// ICP correspondence distances of the coarse-to-fine passes, metres.
    #[arg(long, value_delimiter = ',')]
    pub icp_distances: Option<Vec<f64>>,
    /// Largest camera move ICP may make (its trust region), metres.
    #[arg(long)]
    pub icp_max_correction: Option<f64>,
    /// Altitude of the retrieval-only pose, metres (map frame z).
    #[arg(long)]
    pub altitude: Option<f64>,
    /// Inference backend: tract or onnxruntime.
    #[arg(long, default_value = "tract")]
    pub backend: String,
    /// Inference threads (0 = engine default).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Also write plots into this folder: the trajectory over the map
    /// (`trajectory.svg` on `map.png`), the per-frame confidence, and with
    /// a flight folder's ground truth the position error per frame and
    /// its CDF (`errors`, `error_cdf`; line plots as SVG and PNG).
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
}

type FrameFiles = (
    String,
    PathBuf,
    Option<PathBuf>,
    Option<(
        skyloc_core::camera::Intrinsics,
        skyloc_core::camera::BrownDistortion,
    )>,
    Option<skyloc_core::pose::Pose>,
);

struct Input {
    frames: Vec<FrameFiles>,
    gt: Option<Vec<skyloc_core::pose::Pose>>,
}

fn gather(args: &LocalizeArgs) -> anyhow::Result<Input> {
    let mut input = gather_frames(args)?;
    if let Some(path) = &args.priors {
        let set = skyloc_metrics::pose::read_poses(path, PoseFileKind::WorldToCamera)?;
        for (name, _, _, _, prior) in &mut input.frames {
            let r = set.get(name).ok_or_else(|| {
                BadInput(format!("{}: no prior for frame {name}", path.display()))
            })?;
            *prior = Some(r.pose);
        }
        let unused = set.len().saturating_sub(input.frames.len());
        if unused > 0 {
            eprintln!(
                "warning: {}: {unused} priors name no input frame",
                path.display()
            );
        }
    }
    Ok(input)
}

fn gather_frames(args: &LocalizeArgs) -> anyhow::Result<Input> {
    if let [one] = args.inputs.as_slice()
        && one.join("flight.json").exists()
    {
        let (flight, samples) = load_flight(one)?;
        let mut frames = Vec::new();
        for (s, f) in samples.iter().zip(&flight.frames) {
            let image = match &args.variant {
                Some(v) => s
                    .variants
                    .iter()
                    .find(|(k, _)| k == v)
                    .map(|(_, p)| p.clone())
                    .ok_or_else(|| {
                        BadInput(format!(
                            "{}: frame {} has no variant '{v}'",
                            one.display(),
                            s.name
                        ))
                    })?,
                None => s.image.clone(),
            };
            let k = flight.intrinsics(f)?;
            let dist = flight
                .cameras
                .get(&f.camera)
                .map(skyloc_io::flight::FlightCamera::distortion)
                .unwrap_or_default();
            frames.push((
                s.name.clone(),
                image,
                s.depth.clone(),
                Some((k, dist)),
                s.prior,
            ));
        }
        return Ok(Input {
            frames,
            gt: Some(samples.iter().map(|s| s.pose).collect()),
        });
    }
    let mut frames = Vec::new();
    for i in &args.inputs {
        for p in crate::enhance::images_in(i)? {
            let name = p.file_stem().map_or_else(
                || p.display().to_string(),
                |s| s.to_string_lossy().into_owned(),
            );
            frames.push((name, p, None, None, None));
        }
    }
    Ok(Input { frames, gt: None })
}

/// The ortho and DSM tiles of the matching stage: `--ortho` (else the
/// input flight's, else the `--dsm-from` flight's ortho) over `--dsm` and
/// `--dsm-from` (else the input flight's DSM). Empty when there is none.
fn match_files(args: &LocalizeArgs) -> anyhow::Result<(Vec<PathBuf>, Vec<PathBuf>)> {
    let read = |f: &Path| -> anyhow::Result<(Vec<PathBuf>, Vec<PathBuf>)> {
        let flight = Flight::read(f)?;
        let files = |v: &[String]| v.iter().map(|d| Flight::resolve(f, d)).collect();
        Ok((files(&flight.map.ortho), files(&flight.map.dsm)))
    };
    let input = match args.inputs.as_slice() {
        [one] if one.join("flight.json").exists() => Some(read(one)?),
        _ => None,
    };
    let from = args.dsm_from.as_deref().map(read).transpose()?;
    let mut ortho = args.ortho.clone();
    for (o, _) in input.iter().chain(&from) {
        if ortho.is_empty() {
            ortho.clone_from(o);
        }
    }
    let mut dsm = args.dsm.clone();
    if let Some((_, d)) = &from {
        dsm.extend(d.iter().cloned());
    }
    if dsm.is_empty()
        && let Some((_, d)) = &input
    {
        dsm.clone_from(d);
    }
    Ok((ortho, dsm))
}

/// The matching stage's map, when matching is on and the map has an ortho
/// and a DSM (else `None`, with a note when an ortho was given).
fn match_map(args: &LocalizeArgs) -> anyhow::Result<Option<MatchMap>> {
    if args.no_match {
        return Ok(None);
    }
    let (ortho, dsm) = match_files(args)?;
    if ortho.is_empty() {
        return Ok(None);
    }
    if dsm.is_empty() {
        eprintln!(
            "no DSM for the ortho (--dsm, --dsm-from or the flight's map.dsm): no matching stage"
        );
        return Ok(None);
    }
    let t = std::time::Instant::now();
    let detector = args
        .keypoint_model
        .as_deref()
        .map(|m| -> anyhow::Result<skyloc_pose::fine::SharedDetector> {
            let d = skyloc_match::learned::LearnedDetector::load(
                m,
                &skyloc_nn::InferOptions::default(),
                skyloc_match::learned::LearnedParams::default(),
            )
            .map_err(|e| BadInput(format!("{}: {e}", m.display())))?;
            Ok(std::sync::Arc::new(d))
        })
        .transpose()?;
    let m = MatchMap::build_with(&ortho, &dsm, &skyloc_match::MapParams::default(), detector)?;
    eprintln!(
        "matching map: {} ortho tile(s), {} keypoints ({:.1} s)",
        m.tiles.len(),
        m.keypoints(),
        t.elapsed().as_secs_f64()
    );
    Ok(Some(m))
}

fn map_cloud(args: &LocalizeArgs) -> anyhow::Result<Option<Vec<[f64; 3]>>> {
    let mut files = args.dsm.clone();
    if let Some(f) = &args.dsm_from {
        let flight = Flight::read(f)?;
        files.extend(flight.map.dsm.iter().map(|d| Flight::resolve(f, d)));
    }
    if files.is_empty() {
        return Ok(None);
    }
    Ok(Some(dsm_cloud(&files, args.dsm_step)?))
}

/// Runs `skyloc localize`.
pub fn run(args: LocalizeArgs) -> anyhow::Result<()> {
    // Before the work, so a folder that cannot be made fails early.
    if let Some(parent) = args.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|e| {
            BadInput(format!(
                "-o {}: cannot create the folder {}: {e}",
                args.out.display(),
                parent.display()
            ))
        })?;
    }
    if let Some(dir) = &args.plots {
        std::fs::create_dir_all(dir).map_err(|e| {
            BadInput(format!(
                "--plots {}: cannot create the folder: {e}",
                dir.display()
            ))
        })?;
    }
    let opts = crate::enhance::infer_options(&args.backend, args.threads)?;
    let regressor = match &args.model {
        Some(p) => PoseRegressor::load(p, &opts)?,
        None => skyloc_pose::builtin::regressor(&opts)?,
    };
    let retrieval = crate::embed::retrieval_model(args.features_run.as_deref(), &opts)?;
    let (features, size) = (&retrieval.model, retrieval.size);
    let input = gather(&args)?;
    let cloud = if args.no_icp { None } else { map_cloud(&args)? };
    eprintln!(
        "map: {} (embedding tiles{})",
        args.map.display(),
        cloud
            .as_ref()
            .map_or(String::new(), |c| format!(", {} cloud points", c.len()))
    );
    let map = MapIndex::build(&args.map, features, size, cloud.as_deref())?;
    let views = load_views(&args, &retrieval.bytes, size, &map)?;
    let matcher = match_map(&args)?;
    if let Some(r) = args.prior_radius
        && !(r.is_finite() && r > 0.0)
    {
        return Err(BadInput(format!("--prior-radius {r}: need a positive distance")).into());
    }
    let enhancer = Enhancer::builtin(
        &opts,
        EnhanceParams {
            gate_luminance: DEFAULT_LOW_LIGHT_LUMINANCE,
            ..EnhanceParams::default()
        },
    )?;
    let params = LocalizeParams {
        enhance: if args.no_enhance {
            EnhanceMode::Off
        } else {
            EnhanceMode::Auto
        },
        retrieval: !args.no_retrieval,
        views: !args.no_views,
        regression: !args.no_regression,
        snap_to_tile: !args.no_snap,
        coarse_from_prior: args.from_prior,
        icp: !args.no_icp,
        retrieval_altitude_m: args.altitude,
        icp_params: icp_params(&args)?,
        matching: !args.no_match,
        fine: skyloc_pose::fine::FineParams {
            max_candidates: args.match_candidates,
            ..Default::default()
        },
        prior_radius_m: args.prior_radius,
        ..LocalizeParams::default()
    };
    let loc = Localizer {
        params,
        regressor: Some(&regressor),
        features: Some((features, size)),
        enhancer: Some(&enhancer),
        map: &map,
        views: views.as_ref(),
        matcher: matcher.as_ref(),
    };
    let n = input.frames.len();
    let names: Vec<String> = input.frames.iter().map(|f| f.0.clone()).collect();
    let key = skyloc_pose::views::model_digest(
        (run_key(&args, &retrieval.bytes, &map, cloud.as_deref())?
            + &match_key(&args, matcher.as_ref())?)
            .as_bytes(),
    );
    let frame_keys: Vec<String> = input
        .frames
        .iter()
        .map(|(_, image, depth, _, _)| frame_key(image, depth.as_deref()))
        .collect();
    let (mut checkpoint, resumed) = Checkpoint::open(&args.out, &key, &names)?;
    if resumed.replaced_other {
        eprintln!(
            "{}: a checkpoint of other settings, inputs or models: starting over",
            skyloc_pose::resume::path_of(&args.out).display()
        );
    }
    let resumed = (0..n)
        .filter(|&i| reusable(&checkpoint, &frame_keys, i).is_some())
        .count();
    if resumed > 0 {
        eprintln!(
            "resuming: {resumed} of {n} frames already localised ({})",
            skyloc_pose::resume::path_of(&args.out).display()
        );
    }
    let mut lines = String::new();
    let mut report = Vec::new();
    let mut estimates = Vec::new();
    let mut ms = Vec::new();
    let mut icp_s = Vec::new();
    let mut confidence = Vec::new();
    for (i, (name, image, depth, k, prior)) in input.frames.iter().enumerate() {
        let done = match reusable(&checkpoint, &frame_keys, i).cloned() {
            Some(d) => d,
            None => {
                let mut d = localize_frame(&loc, &args, name, image, depth.as_deref(), *k, *prior)?;
                d.frame_key.clone_from(&frame_keys[i]);
                // Read back before it is kept, so a checkpointed pose always reads.
                exact_pose(&d.entry["pose"])
                    .with_context(|| format!("frame {name}: the localised pose"))?;
                checkpoint.push(i, name, d.clone())?;
                d
            }
        };
        // Fresh and resumed frames are read back the same way, so a resumed
        // run writes what an uninterrupted one does.
        let e = &done.entry;
        ms.push(e["ms_without_icp"].as_f64().unwrap_or(f64::NAN));
        if let Some(s) = e["icp"]["seconds"].as_f64() {
            icp_s.push(s);
        }
        confidence.push(e["confidence"].as_f64().unwrap_or(f64::NAN));
        estimates.push(exact_pose(&e["pose"]).map_err(|err| {
            BadInput(format!(
                "{}: frame {name}: {err} (delete the checkpoint to start over)",
                skyloc_pose::resume::path_of(&args.out).display()
            ))
        })?);
        if let Some(l) = &done.line {
            lines.push_str(l);
        }
        report.push(done.entry);
        if (i + 1) % 25 == 0 || i + 1 == n {
            eprintln!("localised {}/{n}", i + 1);
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let mut summary = json!({
        "frames": n,
        "localised": estimates.iter().filter(|e| e.is_some()).count(),
        "mean_ms_without_icp": mean(&ms),
        "mean_icp_s": mean(&icp_s),
        "retrieval_model": {
            "label": retrieval.label,
            "digest": skyloc_pose::views::model_digest(&retrieval.bytes),
            "input_size": size,
        },
        "frames_detail": report,
    });
    let method = method_name(&args, views.is_some(), matcher.is_some());
    if let Some(gt) = &input.gt {
        let cond = args.variant.clone().unwrap_or_else(|| "day".into());
        let row = evaluate(&method, &cond, gt, &estimates)?;
        println!("{}", markdown(std::slice::from_ref(&row)));
        summary["evaluation"] = serde_json::to_value(&row)?;
    }
    // Everything that can fail before the outputs: the evaluation above,
    // then the plots; the checkpoint goes last, so a failure on the way
    // keeps the finished frames for a rerun.
    if let Some(dir) = &args.plots {
        let files = crate::localize_plots::write(
            dir,
            &args.map,
            &crate::localize_plots::RunPlots {
                label: &method,
                estimates: &estimates,
                confidence: &confidence,
                gt: input.gt.as_deref(),
            },
        )?;
        println!("plots: {} in {}", files.join(", "), dir.display());
    }
    let json_path = args.out.with_extension("json");
    let json_bytes = serde_json::to_vec_pretty(&summary)?;
    skyloc_core::fsutil::write_bytes_atomic(&args.out, lines.as_bytes())?;
    skyloc_core::fsutil::write_bytes_atomic(&json_path, &json_bytes)?;
    checkpoint.finish()?;
    let icp_note = if icp_s.is_empty() {
        String::new()
    } else {
        format!(", ICP {:.3} s/frame", mean(&icp_s))
    };
    println!(
        "wrote {} ({} of {n} frames localised; {:.1} ms/frame without ICP{icp_note}) and {}",
        args.out.display(),
        estimates.iter().filter(|e| e.is_some()).count(),
        mean(&ms),
        json_path.display()
    );
    Ok(())
}

/// Frame `i` of the checkpoint when its image and depth bytes still match
/// `frame_keys[i]`.
fn reusable<'a>(c: &'a Checkpoint, frame_keys: &[String], i: usize) -> Option<&'a Done> {
    c.done
        .get(i)?
        .as_ref()
        .filter(|d| frame_keys.get(i) == Some(&d.frame_key))
}

/// Localises one frame: its pose-file line and report entry.
fn localize_frame(
    loc: &Localizer<'_>,
    args: &LocalizeArgs,
    name: &str,
    image: &Path,
    depth: Option<&Path>,
    k: Option<(
        skyloc_core::camera::Intrinsics,
        skyloc_core::camera::BrownDistortion,
    )>,
    prior: Option<Pose>,
) -> anyhow::Result<Done> {
    let img = read_rgb(image)?;
    let depth = match depth {
        Some(d) if !args.no_icp => Some(skyloc_io::raster::read_f32(d)?),
        _ => None,
    };
    let r = loc.localize(&FrameInput {
        name: name.to_owned(),
        image: img,
        depth,
        intrinsics: k.map(|k| k.0),
        distortion: k.map(|k| k.1).unwrap_or_default(),
        prior,
    })?;
    let line = r
        .pose
        .as_ref()
        .map(|p| skyloc_metrics::pose::pose_line(name, p));
    let entry = json!({
        "name": r.name,
        "localised": r.pose.is_some(),
        "reason": r.reason,
        "confidence": r.confidence,
        "enhanced": r.enhanced,
        "tile": r.tile.as_ref().map(|t| t.0.clone()),
        "tile_score": r.tile.as_ref().map(|t| t.1),
        "pose": r.pose.as_ref().map(PoseRecord::from_pose),
        "coarse": r.coarse.as_ref().map(PoseRecord::from_pose),
        "view": r.view.as_ref().map(|v| json!({
            "best": v.best, "score": v.score, "support": v.support, "center": v.center,
        })),
        "icp": r.icp.as_ref().map(|s| json!({
            "fitness": s.fitness, "rmse_m": s.rmse_m, "iterations": s.iterations,
            "points": s.points, "correction_m": s.correction_m, "accepted": s.accepted, "stop": s.stop, "seconds": s.seconds,
            "yaw_offset_deg": s.yaw_offset_deg, "hypotheses": s.hypotheses,
        })),
        "match": r.matched.as_ref().map(|m| json!({
            "accepted": m.accepted, "reason": m.reason, "inliers": m.inliers, "matches": m.matches,
            "frame_keypoints": m.frame_keypoints, "map_keypoints": m.map_keypoints,
            "reprojection_rmse_px": finite(m.rmse_px), "position_sigma_m": finite(m.position_sigma_m),
            "rotation_sigma_deg": finite(m.rotation_sigma_deg), "candidate": m.candidate,
            "candidate_xy": m.candidate_xy, "tried": m.tried, "seconds": m.seconds,
        })),
        "ms_without_icp": r.ms_without_icp,
    });
    Ok(Done {
        frame_key: String::new(),
        line,
        entry,
    })
}

/// The pose of a report entry's `pose` record (null: not localised), bit
/// for bit as written.
fn exact_pose(v: &serde_json::Value) -> anyhow::Result<Option<Pose>> {
    if v.is_null() {
        return Ok(None);
    }
    let r: PoseRecord = serde_json::from_value(v.clone())?;
    let [w, x, y, z] = r.q_wxyz;
    Ok(Some(Pose::new(Quat::from_unit_exact(w, x, y, z)?, r.t)))
}

/// The blake3 hex digest of a file's bytes, `-` when it cannot be read.
fn file_digest(path: &Path) -> String {
    std::fs::read(path).map_or_else(|_| "-".into(), |b| skyloc_pose::views::model_digest(&b))
}

/// The little-endian bytes of `f64`s or `f32`s, for digests.
fn f64_bytes(v: impl Iterator<Item = f64>) -> Vec<u8> {
    v.flat_map(f64::to_le_bytes).collect()
}

/// What a checkpoint must match to be resumed: the skyloc version, every
/// setting (not the output paths), the bytes of every model in use (shipped
/// or given), of the views and of the flight file, the map's tile
/// descriptors (so its tile images and the EffiVGG) and its ICP cloud (so
/// the DSM contents). Each frame's image and depth are checked per frame
/// ([`frame_key`]), so mending one broken image keeps the others.
fn run_key(
    args: &LocalizeArgs,
    retrieval_bytes: &[u8],
    map: &MapIndex,
    cloud: Option<&[[f64; 3]]>,
) -> anyhow::Result<String> {
    let digest = skyloc_pose::views::model_digest;
    let mut settings = args.clone();
    settings.out = PathBuf::new();
    settings.plots = None;
    let mut key = format!(
        "skyloc {}\n{settings:?}\nretrieval {}\nenhancer {}\n",
        env!("CARGO_PKG_VERSION"),
        digest(retrieval_bytes),
        digest(skyloc_enhance::enhance::BUILTIN_MODEL),
    );
    match &args.model {
        Some(m) => key.push_str(&format!("model {}\n", file_digest(m))),
        None => key.push_str(&format!(
            "model {}\nviews {} {}\n",
            digest(skyloc_pose::builtin::MODEL),
            digest(skyloc_pose::builtin::VIEWS_JSON),
            digest(skyloc_pose::builtin::VIEWS_NPY)
        )),
    }
    let views_dir = args.views.clone().or_else(|| {
        args.model
            .as_ref()
            .and_then(|m| m.parent().map(Path::to_path_buf))
    });
    if let Some(d) = views_dir {
        for f in [
            skyloc_pose::views::VIEWS_JSON,
            skyloc_pose::views::VIEWS_NPY,
        ] {
            key.push_str(&format!("{f} {}\n", file_digest(&d.join(f))));
        }
    }
    if let Some(p) = &args.priors {
        key.push_str(&format!("priors {}\n", file_digest(p)));
    }
    if let [one] = args.inputs.as_slice() {
        key.push_str(&format!(
            "flight {}\n",
            file_digest(&one.join("flight.json"))
        ));
    }
    key.push_str(&format!(
        "tiles {} descriptors {}\n",
        file_digest(&args.map.join(skyloc_features::data::TILES_JSON)),
        digest(&f64_bytes(
            map.descriptors.data.iter().map(|&v| f64::from(v))
        ))
    ));
    if let Some(c) = cloud {
        key.push_str(&format!(
            "cloud {}\n",
            digest(&f64_bytes(c.iter().flatten().copied()))
        ));
    }
    Ok(digest(key.as_bytes()))
}

/// The matching map's part of the run key: the ortho and DSM bytes.
fn match_key(args: &LocalizeArgs, matcher: Option<&MatchMap>) -> anyhow::Result<String> {
    if matcher.is_none() {
        return Ok("match -\n".into());
    }
    let (ortho, dsm) = match_files(args)?;
    let mut key = format!(
        "match\ndetector {}\n",
        matcher.map_or_else(String::new, MatchMap::detector_label)
    );
    for f in ortho.iter().chain(&dsm) {
        key.push_str(&format!("{} {}\n", f.display(), file_digest(f)));
    }
    Ok(key)
}

/// `v` when finite (JSON has no NaN).
fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// The digest of one frame's inputs: its image and depth bytes.
fn frame_key(image: &Path, depth: Option<&Path>) -> String {
    let d = depth.map_or_else(|| "-".into(), file_digest);
    skyloc_pose::views::model_digest(format!("{} {d}", file_digest(image)).as_bytes())
}

fn icp_params(args: &LocalizeArgs) -> anyhow::Result<skyloc_pose::localize::IcpRefineParams> {
    let mut p = skyloc_pose::localize::IcpRefineParams {
        yaw_hypotheses: args.icp_headings,
        heading_survivors: args.icp_survivors,
        ..Default::default()
    };
    if let Some(d) = &args.icp_distances {
        if d.is_empty() || d.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(BadInput(format!(
                "--icp-distances: need positive distances, got {d:?}"
            ))
            .into());
        }
        p.max_distances.clone_from(d);
    }
    if let Some(m) = args.icp_max_correction {
        if !(m.is_finite() && m > 0.0) {
            return Err(BadInput(format!(
                "--icp-max-correction: need a positive distance, got {m}"
            ))
            .into());
        }
        p.max_correction_m = m;
    }
    if p.yaw_hypotheses == 0 || p.heading_survivors == 0 {
        return Err(BadInput("--icp-headings and --icp-survivors: need at least 1".into()).into());
    }
    Ok(p)
}

/// Share of a view database's camera centres that must lie on the map
/// (within the map margin of a tile) for it to be that map's database.
const VIEWS_ON_MAP_SHARE: f64 = 0.5;

/// The view database the run uses: `--views`, else one beside `--model`,
/// else (shipped model) the shipped one; checked against the EffiVGG in use
/// and against the map (a database of another place is refused, or, for
/// the shipped one, left out with a note).
fn load_views(
    args: &LocalizeArgs,
    model_bytes: &[u8],
    size: usize,
    map: &MapIndex,
) -> anyhow::Result<Option<ViewIndex>> {
    if args.no_views || args.from_prior {
        return Ok(None);
    }
    let (v, origin) = match (&args.views, &args.model) {
        (Some(d), _) => (ViewIndex::read(d)?, d.display().to_string()),
        (None, Some(m)) => {
            let dir = m.parent().unwrap_or(std::path::Path::new("."));
            if !dir.join(skyloc_pose::views::VIEWS_JSON).exists() {
                eprintln!(
                    "no rendered-view database beside {} (views.json): positions come from the regression",
                    m.display()
                );
                return Ok(None);
            }
            (ViewIndex::read(dir)?, dir.display().to_string())
        }
        (None, None) if args.features_run.is_some() => {
            // The shipped views hold the shipped EffiVGG's descriptors.
            eprintln!(
                "--features-run without --views: no rendered-view database (build one with `skyloc train views --features-run`); positions come from the regression"
            );
            return Ok(None);
        }
        (None, None) => (
            skyloc_pose::builtin::views()?,
            skyloc_pose::builtin::VIEWS_NAME.to_owned(),
        ),
    };
    v.check_model(model_bytes, size, &origin)?;
    let margin = LocalizeParams::default().map_margin_m;
    let on_map = v
        .poses
        .iter()
        .filter(|p| {
            let c = p.camera_center();
            map.covers([c[0], c[1]], margin)
        })
        .count() as f64
        / v.len() as f64;
    if on_map < VIEWS_ON_MAP_SHARE {
        let what = format!(
            "{origin}: only {:.0} % of the rendered views lie on the map {}",
            on_map * 100.0,
            args.map.display()
        );
        if args.views.is_some() || args.model.is_some() {
            return Err(BadInput(format!("{what}: views of another place")).into());
        }
        eprintln!(
            "{what} (the shipped views are of the built-in map): positions come from the regression"
        );
        return Ok(None);
    }
    eprintln!("views: {origin} ({} rendered views)", v.len());
    Ok(Some(v))
}

fn method_name(a: &LocalizeArgs, views: bool, matching: bool) -> String {
    if a.from_prior {
        let mut parts = vec![match a.priors.as_deref().and_then(Path::file_stem) {
            Some(stem) => format!("prior ({})", stem.to_string_lossy()),
            None => "prior".to_owned(),
        }];
        if matching {
            parts.push(match a.prior_radius {
                Some(r) => format!("match within {r} m"),
                None => "match".into(),
            });
        }
        if !a.no_icp {
            parts.push("ICP".into());
        }
        return parts.join(" + ");
    }
    let mut parts = Vec::new();
    if !a.no_enhance {
        parts.push("enhance");
    }
    if !a.no_retrieval {
        parts.push("retrieval");
    }
    if views {
        parts.push("views");
    }
    if !a.no_regression {
        parts.push(if views || a.no_snap || a.no_retrieval {
            "regression"
        } else {
            "regression in tile"
        });
    }
    if matching {
        parts.push("match");
    }
    if !a.no_icp {
        parts.push("ICP");
    }
    parts.join(" + ")
}

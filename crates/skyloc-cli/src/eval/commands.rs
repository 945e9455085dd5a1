//! The `skyloc eval` subcommands: argument structs and report builders.

use super::{OutputArgs, Report};
use anyhow::Context as _;
use clap::{Args, ValueEnum};
use serde::{Deserialize, Serialize};
use skyloc_metrics::colmap::{
    PoseFormat, read_colmap_images, read_kapture_records, read_kapture_trajectories,
};
use skyloc_metrics::plot::{LinePlot, Series, cdf_points};
use skyloc_metrics::pose::{
    Comparison, ConditionMetrics, PRESET_NAMES, PoseError, PoseFileKind, PoseSet, Threshold,
    evaluate_by_condition, evaluate_poses, parse_thresholds, pose_errors, pose_markdown, preset,
    read_condition_map, read_poses,
};
use skyloc_metrics::retrieval::io::{parse_gta_tile_name, read_names, read_pairs};
use skyloc_metrics::retrieval::metrics::{SDM_SCALE_PER_DEGREE, SDM_SCALE_PER_METRE};
use skyloc_metrics::retrieval::{
    DistanceKind, EngineOptions, GalleryLocations, GtaInputs, RetrievalConfig, RetrievalMetrics,
    RetrievalSource, evaluate_gta,
};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Threshold preset used when none is given.
const DEFAULT_PRESET: &str = "aachen_v1_1";
/// Default recall K list (the curve; the table uses 1, 5, 10).
const DEFAULT_RECALL_KS: [usize; 10] = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10];
/// Default radius of the curved rig-sim route (m).
const DEFAULT_CURVE_RADIUS_M: f64 = 20.0;
/// The seed's published rig table (straight route, current vs improved),
/// at (0.25 m, 2°), (0.5 m, 5°), (5 m, 10°).
const SEED_RIG_CURRENT: [f64; 3] = [20.5, 62.5, 70.0];
/// See [`SEED_RIG_CURRENT`].
const SEED_RIG_IMPROVED: [f64; 3] = [39.0, 86.0, 93.0];
/// Default sample maximum of images (8-bit).
const DEFAULT_IMAGE_MAX: f64 = 255.0;

use crate::bad;

// ---------------------------------------------------------------- retrieval

/// Where the gallery locations come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LocationsArg {
    /// GTA-UAV tile names when every gallery name is one and the JSON has
    /// `drone_loc_x_y`; else none.
    Auto,
    /// GTA-UAV tile names `{z}_0_{x}_{y}.png` (error if a name is not one).
    Gta,
    /// No locations (no SDM / Dis).
    None,
}

/// `skyloc eval retrieval`.
#[derive(Debug, Clone, Args)]
pub struct RetrievalArgs {
    /// GTA-UAV-style test JSON (`{same|cross}-area-drone2sate-test.json`).
    #[arg(long, alias = "test-json", value_name = "JSON")]
    pub pairs: PathBuf,
    /// Gallery names, one per line (descriptor row / score column order).
    #[arg(long)]
    pub gallery_names: PathBuf,
    /// Query descriptors (.npy, N x D, f32 or f16).
    #[arg(long, requires_all = ["gallery", "query_names"], conflicts_with_all = ["scores", "ranked"])]
    pub query: Option<PathBuf>,
    /// Gallery descriptors (.npy, rows follow --gallery-names).
    #[arg(long, requires = "query")]
    pub gallery: Option<PathBuf>,
    /// Query names, one per line (descriptor / score row order).
    #[arg(long)]
    pub query_names: Option<PathBuf>,
    /// L2-normalise descriptors before scoring.
    #[arg(long)]
    pub normalize: bool,
    /// A Q x G similarity matrix (.npy, higher is better) instead of descriptors.
    #[arg(long, requires = "query_names", conflicts_with = "ranked")]
    pub scores: Option<PathBuf>,
    /// Ranked lists (`query g1 g2 ...`, best first) instead of descriptors.
    #[arg(long)]
    pub ranked: Option<PathBuf>,
    /// Gallery locations: auto, gta, none.
    #[arg(long, value_enum, default_value_t = LocationsArg::Auto)]
    pub locations: LocationsArg,
    /// Gallery locations from a `name,x,y` CSV (overrides --locations;
    /// `x,y` = lon,lat with --geodesic).
    #[arg(long, value_name = "CSV", conflicts_with = "tiles")]
    pub locations_csv: Option<PathBuf>,
    /// Gallery locations and zoom levels from a skyloc-dataset tile index
    /// (`DS/tiles.json`, any tile scheme, UAV-VisLoc included; overrides
    /// --locations).
    #[arg(long, value_name = "TILES_JSON")]
    pub tiles: Option<PathBuf>,
    /// Distances in WGS-84 geodesic metres between lon/lat (UAV-VisLoc):
    /// queries from `drone_loc_lat_lon`, tiles from the index's
    /// `center_lon_lat` (or a lon,lat CSV).
    #[arg(long)]
    pub geodesic: bool,
    /// Altitude band edges for the per-band breakdown, e.g. 150,250.
    #[arg(long, value_delimiter = ',')]
    pub altitude_edges: Vec<f64>,
    /// K values of Recall@K (the table shows 1, 5, 10).
    #[arg(long, value_delimiter = ',', default_values_t = DEFAULT_RECALL_KS)]
    pub recall_ks: Vec<usize>,
    /// SDM decay per location unit (0.001 for metres).
    #[arg(long, default_value_t = SDM_SCALE_PER_METRE)]
    pub sdm_scale: f64,
    /// DenseUAV's degree variant of SDM (exp(-5000 d), locations in degrees).
    #[arg(long, conflicts_with = "sdm_scale")]
    pub sdm_degrees: bool,
    /// Report title.
    #[arg(long, default_value = "Retrieval")]
    pub title: String,
    #[command(flatten)]
    #[allow(missing_docs)]
    pub output: OutputArgs,
}

fn retrieval_inputs(a: &RetrievalArgs) -> anyhow::Result<GtaInputs> {
    let source = match (&a.query, &a.scores, &a.ranked) {
        (Some(q), None, None) => RetrievalSource::Descriptors {
            query_npy: q.clone(),
            query_names: a
                .query_names
                .clone()
                .ok_or_else(|| bad("--query needs --query-names"))?,
            gallery_npy: a
                .gallery
                .clone()
                .ok_or_else(|| bad("--query needs --gallery"))?,
            normalize: a.normalize,
        },
        (None, Some(s), None) => RetrievalSource::ScoreMatrix {
            scores_npy: s.clone(),
            query_names: a
                .query_names
                .clone()
                .ok_or_else(|| bad("--scores needs --query-names"))?,
        },
        (None, None, Some(r)) => RetrievalSource::RankedLists { path: r.clone() },
        _ => {
            return Err(bad(
                "give exactly one of --query/--gallery (descriptors), --scores or --ranked",
            ));
        }
    };
    let gallery_locations = match (&a.tiles, &a.locations_csv, a.locations) {
        (Some(tiles), _, _) => GalleryLocations::TileIndex(tiles.clone()),
        (None, Some(csv), _) => GalleryLocations::Csv(csv.clone()),
        (None, None, LocationsArg::Gta) => GalleryLocations::GtaTileNames,
        (None, None, LocationsArg::None) => GalleryLocations::None,
        (None, None, LocationsArg::Auto) => {
            let names = read_names(&a.gallery_names)?;
            let tiles = !names.is_empty() && names.iter().all(|n| parse_gta_tile_name(n).is_some());
            let located = !a.geodesic
                && tiles
                && read_pairs(&a.pairs)?
                    .iter()
                    .filter(|r| !r.pair_pos_sate_img_list.is_empty())
                    .all(|r| r.drone_loc_x_y.is_some());
            if located {
                GalleryLocations::GtaTileNames
            } else {
                GalleryLocations::None
            }
        }
    };
    if a.altitude_edges.iter().any(|e| !e.is_finite()) {
        return Err(bad("--altitude-edges: edges must be finite"));
    }
    Ok(GtaInputs {
        pairs_json: a.pairs.clone(),
        gallery_names: a.gallery_names.clone(),
        source,
        gallery_locations,
        altitude_edges: a.altitude_edges.clone(),
        distance: if a.geodesic {
            DistanceKind::Geodesic
        } else {
            DistanceKind::Planar
        },
    })
}

/// What the retrieval report serialises.
#[derive(Debug, Serialize, schemars::JsonSchema)]
struct RetrievalJson<'a> {
    inputs: BTreeMap<&'static str, String>,
    config: &'a RetrievalConfig,
    #[serde(flatten)]
    report: &'a skyloc_metrics::retrieval::RetrievalReport,
}

fn recall_series(name: &str, m: &RetrievalMetrics) -> Series {
    Series {
        name: name.to_string(),
        points: m.recall.iter().map(|a| [a.k as f64, a.value]).collect(),
    }
}

/// `skyloc eval retrieval`.
pub fn retrieval(a: &RetrievalArgs) -> anyhow::Result<Report> {
    if a.recall_ks.is_empty() || a.recall_ks.contains(&0) {
        return Err(bad("--recall-ks: K values must be >= 1"));
    }
    let sdm_scale = if a.sdm_degrees {
        SDM_SCALE_PER_DEGREE
    } else {
        a.sdm_scale
    };
    if !(sdm_scale.is_finite() && sdm_scale > 0.0) {
        return Err(bad("--sdm-scale must be a positive number"));
    }
    let inputs = retrieval_inputs(a)?;
    let mut recall_ks = a.recall_ks.clone();
    recall_ks.sort_unstable();
    recall_ks.dedup();
    let mut cfg = RetrievalConfig {
        recall_ks,
        sdm_scale,
        ..RetrievalConfig::default()
    };
    // SDM@K / Dis@K need K ranked tiles: drop the K beyond a small gallery.
    let n_gallery = read_names(&a.gallery_names)?.len();
    cfg.sdm_ks.retain(|&k| k <= n_gallery);
    cfg.dis_ks.retain(|&k| k <= n_gallery);
    let r = evaluate_gta(&inputs, &cfg, &EngineOptions::default())?;
    let source = match &inputs.source {
        RetrievalSource::Descriptors { normalize, .. } => format!(
            "query and gallery descriptors ({})",
            if *normalize {
                "L2-normalised here"
            } else {
                "used as given"
            }
        ),
        RetrievalSource::ScoreMatrix { .. } => "similarity matrix".into(),
        RetrievalSource::RankedLists { .. } => {
            "ranked lists (gallery items missing from a list rank after it)".into()
        }
    };
    let locations = match &inputs.gallery_locations {
        GalleryLocations::None => "none (no SDM / Dis)".to_string(),
        GalleryLocations::GtaTileNames => {
            "GTA-UAV tile centres from tile names, metre frame (0.45 m per satellite pixel)".into()
        }
        GalleryLocations::Csv(p) => format!("CSV {}", p.display()),
        GalleryLocations::TileIndex(p) => format!("tile index {}", p.display()),
    };
    let mut md = skyloc_metrics::report::retrieval_markdown(&a.title, &r);
    let _ = writeln!(
        md,
        "\n- Ranking input: {source}; gallery locations: {locations}"
    );
    let mut plots = Vec::new();
    let mut series = vec![recall_series("all", &r.all)];
    let rows = skyloc_metrics::report::breakdown_rows(&r);
    series.extend(rows.iter().map(|(label, m)| recall_series(label, m)));
    plots.push((
        "recall_at_k".to_string(),
        LinePlot {
            title: format!("{}: Recall@K", a.title),
            x_label: "K".into(),
            y_label: "Recall@K (%)".into(),
            y_range: Some([0.0, 100.0]),
            steps: false,
            series,
        },
    ));
    if let Some(sp) = &r.all.spatial {
        let mut series = vec![Series {
            name: "all".into(),
            points: sp
                .accuracy_vs_distance
                .iter()
                .map(|p| [p.threshold, p.percent])
                .collect(),
        }];
        for (label, m) in &rows {
            if let Some(s) = &m.spatial {
                series.push(Series {
                    name: label.clone(),
                    points: s
                        .accuracy_vs_distance
                        .iter()
                        .map(|p| [p.threshold, p.percent])
                        .collect(),
                });
            }
        }
        plots.push((
            "accuracy_vs_distance".to_string(),
            LinePlot {
                title: format!("{}: accuracy vs distance (Dis@1 < t)", a.title),
                x_label: "t (location units)".into(),
                y_label: "queries (%)".into(),
                y_range: Some([0.0, 100.0]),
                steps: false,
                series,
            },
        ));
    }
    let inputs_json: BTreeMap<&'static str, String> = [
        ("source", source),
        ("gallery_locations", locations),
        ("pairs", a.pairs.display().to_string()),
        ("gallery_names", a.gallery_names.display().to_string()),
    ]
    .into_iter()
    .collect();
    let mut rep = Report::new(
        "retrieval",
        md,
        &RetrievalJson {
            inputs: inputs_json,
            config: &cfg,
            report: &r,
        },
    )?;
    rep.plots = plots;
    Ok(rep)
}

// ---------------------------------------------------------------- poses

/// Pose file formats on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PoseFormatArg {
    /// `name qw qx qy qz tx ty tz` (world-to-camera).
    Poses,
    /// `name qw qx qy qz cx cy cz` (camera centre instead of t).
    Center,
    /// COLMAP images.txt.
    Colmap,
    /// kapture trajectories.txt.
    Kapture,
}

impl PoseFormatArg {
    fn format(self) -> PoseFormat {
        match self {
            PoseFormatArg::Poses => PoseFormat::WorldToCamera,
            PoseFormatArg::Center => PoseFormat::CameraCenter,
            PoseFormatArg::Colmap => PoseFormat::Colmap,
            PoseFormatArg::Kapture => PoseFormat::Kapture,
        }
    }
}

/// Comparison with thresholds on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ComparisonArg {
    /// error < bound (hloc).
    Strict,
    /// error <= bound (kapture).
    Inclusive,
}

/// Ground truth and estimate pose files (shared by `pose` and `stats`).
#[derive(Debug, Clone, Args)]
pub struct PosePair {
    /// Ground-truth poses.
    #[arg(long)]
    pub gt: PathBuf,
    /// Estimated poses.
    #[arg(long)]
    pub est: PathBuf,
    /// Format of --gt.
    #[arg(long, value_enum, default_value_t = PoseFormatArg::Poses)]
    pub gt_format: PoseFormatArg,
    /// Format of --est.
    #[arg(long, value_enum, default_value_t = PoseFormatArg::Poses)]
    pub est_format: PoseFormatArg,
    /// kapture records_camera.txt naming the --gt trajectory poses by image.
    #[arg(long)]
    pub gt_records: Option<PathBuf>,
    /// kapture records_camera.txt naming the --est trajectory poses by image.
    #[arg(long)]
    pub est_records: Option<PathBuf>,
}

fn load_poses(
    path: &Path,
    format: PoseFormatArg,
    records: Option<&PathBuf>,
) -> anyhow::Result<PoseSet> {
    if records.is_some() && format != PoseFormatArg::Kapture {
        return Err(bad(format!(
            "records_camera.txt given for {} but its format is not kapture",
            path.display()
        )));
    }
    Ok(match format.format() {
        PoseFormat::WorldToCamera => read_poses(path, PoseFileKind::WorldToCamera)?,
        PoseFormat::CameraCenter => read_poses(path, PoseFileKind::CameraCenter)?,
        PoseFormat::Colmap => read_colmap_images(path)?,
        PoseFormat::Kapture => {
            let map = records.map(|r| read_kapture_records(r)).transpose()?;
            read_kapture_trajectories(path, map.as_ref())?
        }
    })
}

impl PosePair {
    fn load(&self) -> anyhow::Result<(PoseSet, PoseSet)> {
        let gt = load_poses(&self.gt, self.gt_format, self.gt_records.as_ref())?;
        let est = load_poses(&self.est, self.est_format, self.est_records.as_ref())?;
        Ok((gt, est))
    }
}

/// `skyloc eval pose`.
#[derive(Debug, Clone, Args)]
pub struct PoseArgs {
    #[command(flatten)]
    #[allow(missing_docs)]
    pub files: PosePair,
    /// Threshold preset (aachen_v1_1, robotcar, cmu, aachen_v1_0_night,
    /// inloc, gangnam, seven_scenes, cambridge).
    #[arg(long, default_value = DEFAULT_PRESET)]
    pub preset: String,
    /// Custom bins `metres,degrees;...`, e.g. "0.25,2;0.5,5;5,10" (overrides --preset).
    #[arg(long)]
    pub thresholds: Option<String>,
    /// Threshold comparison.
    #[arg(long, value_enum, default_value_t = ComparisonArg::Strict)]
    pub comparison: ComparisonArg,
    /// Condition map: `name condition` per line (day/night, season, ...).
    #[arg(long)]
    pub conditions: Option<PathBuf>,
    /// Report title.
    #[arg(long, default_value = "6-DoF localisation")]
    pub title: String,
    #[command(flatten)]
    #[allow(missing_docs)]
    pub output: OutputArgs,
}

fn thresholds_of(preset_name: &str, custom: Option<&str>) -> anyhow::Result<Vec<Threshold>> {
    let th = match custom {
        Some(s) => parse_thresholds(s).context("--thresholds")?,
        None => preset(preset_name).ok_or_else(|| {
            bad(format!(
                "unknown preset '{preset_name}' (known: {})",
                PRESET_NAMES.join(", ")
            ))
        })?,
    };
    if th.is_empty() {
        return Err(bad("no thresholds given"));
    }
    Ok(th)
}

fn cdf_plot(title: &str, x_label: &str, series: Vec<Series>) -> LinePlot {
    LinePlot {
        title: title.to_string(),
        x_label: x_label.to_string(),
        y_label: "queries (%)".into(),
        y_range: Some([0.0, 100.0]),
        steps: true,
        series,
    }
}

#[derive(Debug, Serialize, schemars::JsonSchema)]
struct PoseJson<'a> {
    gt: String,
    est: String,
    thresholds_from: String,
    #[serde(flatten)]
    metrics: &'a ConditionMetrics,
}

/// `skyloc eval pose`.
pub fn pose(a: &PoseArgs) -> anyhow::Result<Report> {
    let th = thresholds_of(&a.preset, a.thresholds.as_deref())?;
    let cmp = match a.comparison {
        ComparisonArg::Strict => Comparison::Strict,
        ComparisonArg::Inclusive => Comparison::Inclusive,
    };
    let (gt, est) = a.files.load()?;
    let errors = pose_errors(&gt, &est)?;
    let (metrics, groups) = match &a.conditions {
        Some(p) => {
            let map = read_condition_map(p)?;
            let m = evaluate_by_condition(&errors, &map, &th, cmp)
                .with_context(|| format!("condition map {}", p.display()))?;
            let mut groups: BTreeMap<String, Vec<&PoseError>> = BTreeMap::new();
            for e in &errors {
                if let Some(c) = map.get(&e.name) {
                    groups.entry(c.clone()).or_default().push(e);
                }
            }
            (m, groups)
        }
        None => (
            ConditionMetrics {
                all: evaluate_poses(&errors, &th, cmp)?,
                conditions: BTreeMap::new(),
            },
            BTreeMap::new(),
        ),
    };
    let thresholds_from = match &a.thresholds {
        Some(s) => format!("custom '{s}'"),
        None => format!("preset {}", a.preset),
    };
    let mut md = pose_markdown(&a.title, &metrics);
    let _ = writeln!(
        md,
        "\n- Thresholds: {thresholds_from}; ground truth {} ({} images), estimates {} ({} poses)",
        a.files.gt.display(),
        gt.len(),
        a.files.est.display(),
        est.len()
    );
    let series_of = |f: &dyn Fn(&PoseError) -> f64| {
        let mut s = vec![Series {
            name: "all".into(),
            points: cdf_points(&errors.iter().map(f).collect::<Vec<_>>(), errors.len()),
        }];
        for (c, es) in &groups {
            s.push(Series {
                name: c.clone(),
                points: cdf_points(&es.iter().map(|&e| f(e)).collect::<Vec<_>>(), es.len()),
            });
        }
        s
    };
    // Missing estimates stay out of the curves (infinite / 180°) but in the
    // denominator.
    let plots = vec![
        (
            "position_error_cdf".to_string(),
            cdf_plot(
                "Position error CDF (missing = failure)",
                "position error (m)",
                series_of(&|e: &PoseError| {
                    if e.localized {
                        e.position_m
                    } else {
                        f64::INFINITY
                    }
                }),
            ),
        ),
        (
            "rotation_error_cdf".to_string(),
            cdf_plot(
                "Rotation error CDF (missing = failure)",
                "rotation error (deg)",
                series_of(&|e: &PoseError| {
                    if e.localized {
                        e.rotation_deg
                    } else {
                        f64::INFINITY
                    }
                }),
            ),
        ),
    ];
    let mut rep = Report::new(
        "pose",
        md,
        &PoseJson {
            gt: a.files.gt.display().to_string(),
            est: a.files.est.display().to_string(),
            thresholds_from,
            metrics: &metrics,
        },
    )?;
    rep.plots = plots;
    Ok(rep)
}

// ---------------------------------------------------------------- rig-sim

/// `skyloc eval rig-sim`.
#[derive(Debug, Clone, Args)]
pub struct RigSimArgs {
    /// Acquisition points per route.
    #[arg(long, default_value_t = 2000)]
    pub points: usize,
    /// Spacing along the route (m).
    #[arg(long, default_value_t = 0.5)]
    pub spacing: f64,
    /// Camera height above ground (m).
    #[arg(long, default_value_t = 1.5)]
    pub height: f64,
    /// Left-right baseline (m).
    #[arg(long, default_value_t = 0.5)]
    pub baseline: f64,
    /// Per-camera localisation success probability.
    #[arg(long, default_value_t = 0.7)]
    pub success: f64,
    /// Horizontal position noise of one localised camera, sigma per axis (m).
    #[arg(long, default_value_t = 0.3)]
    pub sigma: f64,
    /// Radius of the curved route (m).
    #[arg(long, default_value_t = DEFAULT_CURVE_RADIUS_M)]
    pub radius: f64,
    /// Random seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Threshold preset.
    #[arg(long, default_value = DEFAULT_PRESET)]
    pub preset: String,
    /// Custom bins `metres,degrees;...` (overrides --preset).
    #[arg(long)]
    pub thresholds: Option<String>,
    #[command(flatten)]
    #[allow(missing_docs)]
    pub output: OutputArgs,
}

#[derive(Debug, Serialize, schemars::JsonSchema)]
struct RigSimJson<'a> {
    config: &'a skyloc_metrics::rig::RigSimConfig,
    thresholds: &'a [Threshold],
    comparison: &'static str,
    rows: &'a [skyloc_metrics::rig::RigSimRow],
    seed_reference_straight: BTreeMap<&'static str, [f64; 3]>,
}

/// `skyloc eval rig-sim`.
pub fn rig_sim(a: &RigSimArgs) -> anyhow::Result<Report> {
    use skyloc_metrics::rig::{RigSimConfig, Route, rig_sim_markdown, simulate};
    let th = thresholds_of(&a.preset, a.thresholds.as_deref())?;
    let positive = [a.spacing, a.radius];
    if a.points < 2
        || positive.iter().any(|v| !(v.is_finite() && *v > 0.0))
        || ![a.height, a.baseline, a.sigma]
            .iter()
            .all(|v| v.is_finite() && *v >= 0.0)
        || !(0.0..=1.0).contains(&a.success)
    {
        return Err(bad(
            "rig-sim: need points >= 2, spacing and radius > 0, height, baseline, sigma >= 0, success in [0, 1]",
        ));
    }
    let cfg = RigSimConfig {
        points: a.points,
        spacing_m: a.spacing,
        height_m: a.height,
        baseline_m: a.baseline,
        success_rate: a.success,
        sigma_m: a.sigma,
        seed: a.seed,
    };
    let mut rows = simulate(Route::Straight, &cfg, &th)?;
    rows.extend(simulate(Route::Curved(a.radius), &cfg, &th)?);
    let mut md = String::from("## Two-camera rig simulation (seed 004)\n\n");
    let _ = writeln!(
        md,
        "- Set-up: {} acquisition points every {} m, cameras {} m above ground, baseline {} m, per-camera success {:.0} %, horizontal noise N(0, {} m) per axis, orientation errors zero, seed {}",
        cfg.points,
        cfg.spacing_m,
        cfg.height_m,
        cfg.baseline_m,
        100.0 * cfg.success_rate,
        cfg.sigma_m,
        cfg.seed
    );
    let _ = writeln!(
        md,
        "- Methods: current = left camera only; rig = the seed's modification (fuse both cameras through the rig extrinsics); rig_seq = rig + fill a missing frame from its two neighbours"
    );
    let _ = writeln!(
        md,
        "- Success: error < bound (strict), percent of all frames; a frame without a pose fails\n"
    );
    md.push_str(&rig_sim_markdown(&rows, &th));
    let fmt3 = |v: &[f64; 3]| {
        v.iter()
            .map(|x| format!("{x:.1}"))
            .collect::<Vec<_>>()
            .join(" / ")
    };
    let _ = writeln!(
        md,
        "\nSeed's published table (straight, Basic, its own unstated noise model): current {} vs improved {}",
        fmt3(&SEED_RIG_CURRENT),
        fmt3(&SEED_RIG_IMPROVED)
    );
    let seed_ref = [
        ("current", SEED_RIG_CURRENT),
        ("improved", SEED_RIG_IMPROVED),
    ]
    .into_iter()
    .collect();
    Report::new(
        "rig-sim",
        md,
        &RigSimJson {
            config: &cfg,
            thresholds: &th,
            comparison: "strict",
            rows: &rows,
            seed_reference_straight: seed_ref,
        },
    )
}

// ---------------------------------------------------------------- rank

/// `skyloc eval rank`.
#[derive(Debug, Clone, Args)]
pub struct RankArgs {
    /// Leaderboard: CSV `method,condition,v1,v2,...`, JSON
    /// `{"conditions": [..], "methods": [{"name": .., "values": [[..], ..]}]}`,
    /// or a published Markdown pipe table (`.md` / `.txt`: `Method | Day |
    /// Night |` header, `a/b/c` cells, threshold rows skipped).
    #[arg(long)]
    pub leaderboard: PathBuf,
    #[command(flatten)]
    #[allow(missing_docs)]
    pub output: OutputArgs,
}

/// The JSON form of a leaderboard.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct LeaderboardJson {
    conditions: Vec<String>,
    methods: Vec<MethodJson>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MethodJson {
    name: String,
    values: Vec<Vec<f64>>,
}

fn read_leaderboard(path: &Path) -> anyhow::Result<skyloc_metrics::rank::Leaderboard> {
    use skyloc_metrics::rank::{
        Leaderboard, MethodRow, read_leaderboard_csv, read_leaderboard_markdown,
    };
    match skyloc_core::fsutil::extension_lower(path).as_str() {
        "json" => {}
        "md" | "txt" => return Ok(read_leaderboard_markdown(path)?),
        _ => return Ok(read_leaderboard_csv(path)?),
    }
    let text = skyloc_core::fsutil::read_text(path)?;
    let lb: LeaderboardJson = serde_json::from_str(&text).map_err(|e| {
        bad(format!(
            "{}:{}: column {}: {e}",
            path.display(),
            e.line(),
            e.column()
        ))
    })?;
    let mut seen = std::collections::HashSet::new();
    for m in &lb.methods {
        if !seen.insert(m.name.as_str()) {
            return Err(bad(format!(
                "{}: duplicate method '{}'",
                path.display(),
                m.name
            )));
        }
        if m.values.len() != lb.conditions.len()
            || m.values.iter().flatten().any(|v| !v.is_finite())
        {
            return Err(bad(format!(
                "{}: method '{}' needs one finite value list per condition",
                path.display(),
                m.name
            )));
        }
    }
    Ok(Leaderboard {
        conditions: lb.conditions,
        methods: lb
            .methods
            .into_iter()
            .map(|m| MethodRow {
                name: m.name,
                values: m.values,
            })
            .collect(),
    })
}

/// `skyloc eval rank`.
pub fn rank(a: &RankArgs) -> anyhow::Result<Report> {
    use skyloc_metrics::rank::{rank as rank_lb, ranking_markdown};
    let lb = read_leaderboard(&a.leaderboard)?;
    let rankings =
        rank_lb(&lb).with_context(|| format!("leaderboard {}", a.leaderboard.display()))?;
    let mut md = String::from("## Leaderboard ranking\n\n");
    let _ = writeln!(
        md,
        "- Copeland: pairwise over all condition x threshold cells, score = wins - losses; Borda: per-cell ranks (ties share the mean rank), n - rank points"
    );
    let _ = writeln!(
        md,
        "- Balance tie-break inside equal scores: smaller ICB (mean per-condition population std), then smaller CCB (std of per-condition means); competition ranks (1, 2, 2, 4)\n"
    );
    let width = lb.methods.first().map_or(0, |m| m.values.len());
    let _ = writeln!(md, "| method | {} |", lb.conditions.join(" | "));
    let _ = writeln!(md, "|---|{}", "---|".repeat(width));
    for m in &lb.methods {
        let cells: Vec<String> = m
            .values
            .iter()
            .map(|v| {
                v.iter()
                    .map(|x| format!("{x:.1}"))
                    .collect::<Vec<_>>()
                    .join(" / ")
            })
            .collect();
        let _ = writeln!(md, "| {} | {} |", m.name, cells.join(" | "));
    }
    for r in &rankings {
        md.push('\n');
        md.push_str(&ranking_markdown(r));
    }
    Report::new(
        "rank",
        md,
        &RankJson {
            leaderboard: &lb,
            rankings: &rankings,
        },
    )
}

/// What the rank report serialises.
#[derive(Debug, Serialize, schemars::JsonSchema)]
struct RankJson<'a> {
    leaderboard: &'a skyloc_metrics::rank::Leaderboard,
    rankings: &'a [skyloc_metrics::rank::Ranking],
}

// ---------------------------------------------------------------- schemas

/// The JSON Schema (draft 2020-12) of a subcommand's report (`retrieval`,
/// `pose`, `rig-sim`, `rank`, `stats`, `image`), `None` for another name.
/// The report's `command` field is part of it, as a constant.
pub fn report_schema(command: &str) -> Option<serde_json::Value> {
    let schema = match command {
        "retrieval" => schemars::schema_for!(RetrievalJson<'static>),
        "pose" => schemars::schema_for!(PoseJson<'static>),
        "rig-sim" => schemars::schema_for!(RigSimJson<'static>),
        "rank" => schemars::schema_for!(RankJson<'static>),
        "stats" => schemars::schema_for!(StatsJson),
        "image" => schemars::schema_for!(ImageJson),
        _ => return None,
    };
    let mut v = schema.to_value();
    if let Some(obj) = v.as_object_mut() {
        obj.insert(
            "$id".into(),
            format!("{SCHEMA_BASE}eval-{command}.schema.json").into(),
        );
        obj.insert(
            "title".into(),
            format!("skyloc eval {command} report").into(),
        );
        if let Some(props) = obj.get_mut("properties").and_then(|p| p.as_object_mut()) {
            props.insert(
                "command".into(),
                serde_json::json!({ "const": command, "description": "The subcommand that wrote the report." }),
            );
        }
        match obj.get_mut("required").and_then(|r| r.as_array_mut()) {
            Some(req) => req.push("command".into()),
            None => {
                obj.insert("required".into(), serde_json::json!(["command"]));
            }
        }
    }
    Some(v)
}

/// Subcommands with a report schema, in `skyloc eval --help` order.
pub const SCHEMA_COMMANDS: [&str; 6] = ["retrieval", "pose", "rig-sim", "rank", "stats", "image"];

/// `$id` prefix of the published schemas (the files live in `docs/schemas/`).
const SCHEMA_BASE: &str = "https://example.invalid/skyloc/";

// ---------------------------------------------------------------- stats

/// `skyloc eval stats`: per-frame errors of matched poses, or of a list of
/// error values.
#[derive(Debug, Clone, Args)]
pub struct StatsArgs {
    /// Ground-truth poses (with --est).
    #[arg(long, requires = "est", conflicts_with = "errors")]
    pub gt: Option<PathBuf>,
    /// Estimated poses (with --gt).
    #[arg(long, requires = "gt")]
    pub est: Option<PathBuf>,
    /// Format of --gt.
    #[arg(long, value_enum, default_value_t = PoseFormatArg::Poses)]
    pub gt_format: PoseFormatArg,
    /// Format of --est.
    #[arg(long, value_enum, default_value_t = PoseFormatArg::Poses)]
    pub est_format: PoseFormatArg,
    /// Error values instead of poses: one number per line (`#` comments).
    #[arg(long)]
    pub errors: Option<PathBuf>,
    /// RPE frame gap.
    #[arg(long, default_value_t = 1)]
    pub rpe_delta: usize,
    /// Require every ground-truth frame to have an estimate.
    #[arg(long)]
    pub require_all: bool,
    #[command(flatten)]
    #[allow(missing_docs)]
    pub output: OutputArgs,
}

/// A statistic that may not apply (too few or degenerate frames).
#[derive(Debug, Serialize, schemars::JsonSchema)]
#[serde(untagged)]
enum Maybe<T> {
    Value(T),
    NotApplicable { not_applicable: String },
}

impl<T> Maybe<T> {
    fn of(r: skyloc_metrics::Result<T>) -> Self {
        match r {
            Ok(v) => Maybe::Value(v),
            Err(e) => Maybe::NotApplicable {
                not_applicable: e.to_string(),
            },
        }
    }
}

#[derive(Debug, Serialize, schemars::JsonSchema)]
struct AteJson {
    scale: f64,
    rotation: [f64; 4],
    translation: [f64; 3],
    position: skyloc_metrics::stats::ErrorStats,
}

#[derive(Debug, Serialize, schemars::JsonSchema)]
struct StatsJson {
    source: String,
    frames: usize,
    missing: usize,
    std_convention: &'static str,
    position: skyloc_metrics::stats::ErrorStats,
    #[serde(skip_serializing_if = "Option::is_none")]
    rotation_deg: Option<skyloc_metrics::stats::ErrorStats>,
    #[serde(skip_serializing_if = "Option::is_none")]
    ate_se3: Option<Maybe<AteJson>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    ate_sim3: Option<Maybe<AteJson>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    rpe: Option<Maybe<skyloc_metrics::stats::Rpe>>,
}

fn read_error_values(path: &Path) -> anyhow::Result<Vec<f64>> {
    let text = skyloc_core::fsutil::read_text(path)?;
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let l = raw.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        match l.parse::<f64>() {
            Ok(v) if v.is_finite() => out.push(v),
            _ => {
                return Err(bad(format!(
                    "{}:{}: '{l}' is not a finite number",
                    path.display(),
                    i + 1
                )));
            }
        }
    }
    if out.is_empty() {
        return Err(bad(format!("{}: no error values", path.display())));
    }
    Ok(out)
}

fn stats_row(md: &mut String, label: &str, s: &skyloc_metrics::stats::ErrorStats) {
    let _ = writeln!(
        md,
        "| {label} | {} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} | {:.4} |",
        s.count, s.rmse, s.mean, s.median, s.std_population, s.min, s.max
    );
}

/// `skyloc eval stats`.
pub fn stats(a: &StatsArgs) -> anyhow::Result<Report> {
    use skyloc_metrics::stats::{ate, error_stats, rpe};
    let mut md = String::from("## Error statistics\n\n");
    let _ = writeln!(
        md,
        "- std = population (divide by n); median as numpy; RMSE = sqrt(mean(e^2)); positions in metres, rotations in degrees"
    );
    let mut plots = Vec::new();
    let json = match (&a.gt, &a.est, &a.errors) {
        (None, None, Some(p)) => {
            let e = read_error_values(p)?;
            let s = error_stats(&e)?;
            let _ = writeln!(md, "- Values: {} ({} values)\n", p.display(), e.len());
            let _ = writeln!(md, "| | n | RMSE | mean | median | std | min | max |");
            let _ = writeln!(md, "|---|---|---|---|---|---|---|---|");
            stats_row(&mut md, "error", &s);
            plots.push((
                "error_cdf".to_string(),
                cdf_plot(
                    "Error CDF",
                    "error",
                    vec![Series {
                        name: "error".into(),
                        points: cdf_points(&e, e.len()),
                    }],
                ),
            ));
            StatsJson {
                source: p.display().to_string(),
                frames: e.len(),
                missing: 0,
                std_convention: "population",
                position: s,
                rotation_deg: None,
                ate_se3: None,
                ate_sim3: None,
                rpe: None,
            }
        }
        (Some(gt_path), Some(est_path), None) => {
            let gt = load_poses(gt_path, a.gt_format, None)?;
            let est = load_poses(est_path, a.est_format, None)?;
            let errors = pose_errors(&gt, &est)?;
            let missing = errors.iter().filter(|e| !e.localized).count();
            if a.require_all && missing > 0 {
                let first = errors
                    .iter()
                    .find(|e| !e.localized)
                    .map_or("", |e| e.name.as_str());
                return Err(bad(format!(
                    "{}: {missing} ground-truth frames have no estimate (first '{first}')",
                    est_path.display()
                )));
            }
            // Matched frames in ground-truth order.
            let matched: Vec<(&skyloc_core::pose::Pose, &skyloc_core::pose::Pose)> = gt
                .records
                .iter()
                .filter_map(|g| est.get(&g.name).map(|e| (&g.pose, &e.pose)))
                .collect();
            if matched.is_empty() {
                return Err(bad(format!(
                    "{}: no estimate matches a ground-truth name in {}",
                    est_path.display(),
                    gt_path.display()
                )));
            }
            let pos: Vec<f64> = errors
                .iter()
                .filter(|e| e.localized)
                .map(|e| e.position_m)
                .collect();
            let rot: Vec<f64> = errors
                .iter()
                .filter(|e| e.localized)
                .map(|e| e.rotation_deg)
                .collect();
            let ps = error_stats(&pos)?;
            let rs = error_stats(&rot)?;
            let gc: Vec<[f64; 3]> = matched.iter().map(|(g, _)| g.camera_center()).collect();
            let ec: Vec<[f64; 3]> = matched.iter().map(|(_, e)| e.camera_center()).collect();
            let ate_of = |with_scale: bool| {
                Maybe::of(ate(&gc, &ec, with_scale).map(|(t, a)| AteJson {
                    scale: a.scale,
                    rotation: t.rotation().to_array(),
                    translation: t.translation(),
                    position: a.position,
                }))
            };
            let (se3, sim3) = (ate_of(false), ate_of(true));
            let gp: Vec<_> = matched.iter().map(|(g, _)| **g).collect();
            let ep: Vec<_> = matched.iter().map(|(_, e)| **e).collect();
            let rp = Maybe::of(rpe(&gp, &ep, a.rpe_delta));
            let _ = writeln!(
                md,
                "- Ground truth {} ({} frames), estimates {}: {} matched, {missing} without estimate (left out of these statistics)",
                gt_path.display(),
                gt.len(),
                est_path.display(),
                matched.len()
            );
            let _ = writeln!(
                md,
                "- ATE: |gt_i - T(est_i)| of camera centres after Umeyama alignment T (SE(3), or Sim(3) with scale); RPE (Sturm et al.) over a gap of {} frames\n",
                a.rpe_delta
            );
            let _ = writeln!(md, "| | n | RMSE | mean | median | std | min | max |");
            let _ = writeln!(md, "|---|---|---|---|---|---|---|---|");
            stats_row(&mut md, "position (m)", &ps);
            stats_row(&mut md, "rotation (°)", &rs);
            let mut na = Vec::new();
            for (label, m) in [("ATE SE(3) (m)", &se3), ("ATE Sim(3) (m)", &sim3)] {
                match m {
                    Maybe::Value(v) => stats_row(&mut md, label, &v.position),
                    Maybe::NotApplicable { not_applicable } => {
                        na.push(format!("{label}: {not_applicable}"));
                    }
                }
            }
            match &rp {
                Maybe::Value(r) => {
                    stats_row(&mut md, "RPE translation (m)", &r.translation);
                    stats_row(&mut md, "RPE rotation (°)", &r.rotation_deg);
                }
                Maybe::NotApplicable { not_applicable } => {
                    na.push(format!("RPE: {not_applicable}"));
                }
            }
            if let Maybe::Value(v) = &sim3 {
                let _ = writeln!(md, "\n- Sim(3) scale: {:.6}", v.scale);
            }
            for n in na {
                let _ = writeln!(md, "- not applicable: {n}");
            }
            plots.push((
                "position_error_cdf".to_string(),
                cdf_plot(
                    "Position error CDF (matched frames)",
                    "position error (m)",
                    vec![Series {
                        name: "raw".into(),
                        points: cdf_points(&pos, errors.len()),
                    }],
                ),
            ));
            StatsJson {
                source: format!("{} vs {}", est_path.display(), gt_path.display()),
                frames: gt.len(),
                missing,
                std_convention: "population (std_sample also given)",
                position: ps,
                rotation_deg: Some(rs),
                ate_se3: Some(se3),
                ate_sim3: Some(sim3),
                rpe: Some(rp),
            }
        }
        _ => return Err(bad("give --gt and --est (poses) or --errors (values)")),
    };
    let mut rep = Report::new("stats", md, &json)?;
    rep.plots = plots;
    Ok(rep)
}

// ---------------------------------------------------------------- image

/// `skyloc eval image`.
#[derive(Debug, Clone, Args)]
pub struct ImageArgs {
    /// The image to assess (PNG, JPEG, TIFF).
    #[arg(long)]
    pub image: PathBuf,
    /// A reference image of the same size for PSNR and SSIM.
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// Largest sample value (MAX in PSNR, the SSIM data range).
    #[arg(long, default_value_t = DEFAULT_IMAGE_MAX)]
    pub max: f64,
    #[command(flatten)]
    #[allow(missing_docs)]
    pub output: OutputArgs,
}

fn load_image(path: &Path) -> anyhow::Result<skyloc_metrics::image::Image> {
    let r = skyloc_io::raster::read_f32(path)?;
    skyloc_metrics::image::Image::new(
        r.width,
        r.height,
        r.bands,
        r.data.iter().map(|&v| f64::from(v)).collect(),
    )
    .with_context(|| format!("image {}", path.display()))
}

#[derive(Debug, Serialize, schemars::JsonSchema)]
struct ImageJson {
    image: String,
    reference: Option<String>,
    max: f64,
    conventions: BTreeMap<&'static str, &'static str>,
    /// Infinite (null) for a noise-free image.
    #[schemars(with = "Option<f64>")]
    snr_db: f64,
    noise_sigma: f64,
    reference_snr_db: Option<f64>,
    psnr_db: Option<f64>,
    ssim: Option<skyloc_metrics::image::SsimReport>,
}

/// `skyloc eval image`.
pub fn image(a: &ImageArgs) -> anyhow::Result<Report> {
    use skyloc_metrics::image::{noise_sigma, psnr, snr_db, ssim};
    if !(a.max.is_finite() && a.max > 0.0) {
        return Err(bad("--max must be a positive number"));
    }
    let img = load_image(&a.image)?;
    let snr = snr_db(&img).with_context(|| format!("image {}", a.image.display()))?;
    let sigma = noise_sigma(&img).with_context(|| format!("image {}", a.image.display()))?;
    let (rsnr, ps, ss) = match &a.reference {
        Some(rp) => {
            let r = load_image(rp)?;
            let ctx = || format!("{} vs {}", a.image.display(), rp.display());
            (
                Some(snr_db(&r).with_context(ctx)?),
                Some(psnr(&r, &img, a.max).with_context(ctx)?),
                Some(ssim(&r, &img, a.max).with_context(ctx)?),
            )
        }
        None => (None, None, None),
    };
    let conventions: BTreeMap<&'static str, &'static str> = [
        ("psnr", "10 log10(MAX^2 / MSE) over all samples and channels"),
        (
            "ssim",
            "Gaussian 11x11, sigma 1.5, K1 0.01, K2 0.03, population covariance; on BT.601 luminance and per channel",
        ),
        (
            "snr",
            "no-reference 20 log10(mean / std) of the BT.601 luminance (population std)",
        ),
        (
            "noise",
            "no-reference noise sigma of the luminance (Immerkaer 1996), in image units",
        ),
    ]
    .into_iter()
    .collect();
    let mut md = String::from("## Image quality\n\n");
    for (k, v) in &conventions {
        let _ = writeln!(md, "- {}: {v}", k.to_uppercase());
    }
    let _ = writeln!(
        md,
        "- MAX = {}; image {} ({} x {} x {})\n",
        a.max,
        a.image.display(),
        img.width,
        img.height,
        img.channels
    );
    let _ = writeln!(
        md,
        "| image | SNR (dB) | noise sigma | PSNR (dB) | SSIM (luminance) | SSIM (channel mean) |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|");
    let opt = |v: Option<f64>, d: usize| v.map_or_else(|| "-".to_string(), |x| format!("{x:.d$}"));
    let _ = writeln!(
        md,
        "| {} | {snr:.2} | {sigma:.4} | {} | {} | {} |",
        a.image.display(),
        opt(ps, 2),
        opt(ss.as_ref().map(|s| s.luminance), 4),
        opt(ss.as_ref().map(|s| s.channel_mean), 4)
    );
    if let (Some(rp), Some(v)) = (&a.reference, rsnr) {
        let _ = writeln!(
            md,
            "| {} (reference) | {v:.2} | - | - | - | - |",
            rp.display()
        );
    }
    Report::new(
        "image",
        md,
        &ImageJson {
            image: a.image.display().to_string(),
            reference: a.reference.as_ref().map(|p| p.display().to_string()),
            max: a.max,
            conventions,
            snr_db: snr,
            noise_sigma: sigma,
            reference_snr_db: rsnr,
            psnr_db: ps,
            ssim: ss,
        },
    )
}

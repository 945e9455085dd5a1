//! `skyloc report`: one report of a localisation run, as `report.html`,
//! `report.md` and `report.json` with a `figures/` folder beside them.
//!
//! - Retrieval on the map dataset's test pairs with the shipped EffiVGG
//!   and the raw-pixel baseline, in MMGEO table 2's layout (cross-area and
//!   same-area R@1, R@5, AP, SDM@3, Dis@1; night queries raw and
//!   enhanced), Recall@K and accuracy-vs-distance curves, and queries with
//!   their top-5 tiles framed green
//!   (positive), orange (semi-positive) or red (wrong).
//! - Localisation from `skyloc localize` reports: LumiLoc table 2's layout
//!   (position RMSE, max and std per condition), 6-DoF threshold accuracy,
//!   error CDFs, trajectories over the map, ICP before/after (a table, an
//!   error CDF, and a frame's pixels placed on the map through its depth
//!   with the pose before and after ICP).
//! - Low-light enhancement: night / enhanced / day pictures and the SNR of
//!   each set (LumiLoc table 1: noon vs evening), PSNR / SSIM against day.
//!
//! Positions are compared as camera centres in the flight's world frame
//! (metres); the trajectory plots use the dataset's loc frame (metres from
//! the map's top-left corner, y south), as the tiles do.

use crate::bad;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::Args;
use serde::Deserialize;
use serde_json::{Value, json};
use skyloc_core::fsutil::write_bytes_atomic;
use skyloc_core::pose::Pose;
use skyloc_dataset::tiles::TileIndex;
use skyloc_features::data::{CROSS_TEST_JSON, RetrievalData, SAME_TEST_JSON, Split, load_stack};
use skyloc_io::flight::PoseRecord;

use skyloc_features::retrieve::top_k;
use skyloc_features::train::{RetrievalRow, embed_stack, score_report, thumbnail_descriptors};
use skyloc_metrics::plot::{LinePlot, Series, cdf_points};
use skyloc_metrics::pose::pose_errors_indexed;
use skyloc_metrics::retrieval::RetrievalMetrics;
use skyloc_nn::Tensor;
use skyloc_pose::data::{PoseSample, load_flight};
use skyloc_pose::eval::{PoseRow, UAV_THRESHOLDS};
use skyloc_report::doc::{Block, Document, Figure, Table};
use skyloc_report::figures::{self, Mark, PlacedTile};
use skyloc_report::track::{Background, Track, TrackPlot};

/// The same-area training pairs of a dataset.
use skyloc_dataset::layout::SAME_TRAIN_JSON;
/// Figures folder inside the output folder.
const FIGURES: &str = "figures";
/// Queries shown with their top tiles, by default.
const DEFAULT_EXAMPLES: usize = 6;
/// Tiles shown per query.
const STRIP_K: usize = 5;
/// Cell side of the picture grids, pixels.
const CELL_PX: u32 = 160;
/// Cell of the enhancement grid (4:3, as the frames).
const FRAME_CELL_PX: [u32; 2] = [240, 180];
/// Longest side of the map picture under the trajectories, pixels.
pub(crate) const MAP_PX: f64 = 1024.0;
/// Frames shown night / enhanced / day.
const ENHANCE_EXAMPLES: usize = 4;
/// SDM is a fraction in [0, 1]; MMGEO prints it in percent.
const SDM_PERCENT: f64 = 100.0;
/// Position errors below this are drawn at it in the log10 CDFs (1 mm):
/// an exact estimate would otherwise stretch the axis to -308.
pub(crate) const ERROR_FLOOR_M: f64 = 1e-3;
/// Largest value of an 8-bit channel (PSNR / SSIM peak).
const PEAK_8BIT: f64 = 255.0;

/// Arguments of `skyloc report`.
#[derive(Debug, Args)]
pub struct ReportArgs {
    /// Output folder: report.html, report.md, report.json, figures/.
    #[arg(short, long)]
    pub out: PathBuf,
    /// The flight folder (ground truth, night variants).
    #[arg(long)]
    pub flight: PathBuf,
    /// The dataset folder used as the map (tiles.json, satellite/, pair
    /// files).
    #[arg(long)]
    pub map: PathBuf,
    /// A `skyloc localize` report (the .json beside the pose file);
    /// repeat for several runs.
    #[arg(long = "localize", value_name = "JSON")]
    pub localize: Vec<PathBuf>,
    /// Enhanced night frames (`skyloc enhance` output) for the
    /// enhancement section.
    #[arg(long, value_name = "DIR")]
    pub enhanced: Option<PathBuf>,
    /// The flight variant with the night frames.
    #[arg(long, default_value = "night")]
    pub variant: String,
    /// Skip the retrieval section (no embedding).
    #[arg(long)]
    pub no_retrieval: bool,
    /// Also evaluate retrieval on every drone image of the dataset (the
    /// same-area train and test files together): for a dataset the shipped
    /// model was not trained on, all of them are held out.
    #[arg(long)]
    pub all_queries: bool,
    /// Queries shown with their top-5 tiles.
    #[arg(long, default_value_t = DEFAULT_EXAMPLES)]
    pub examples: usize,
    /// Report title.
    #[arg(long, default_value = "skyloc report")]
    pub title: String,
    /// Retrieval with a `skyloc train features` run folder (its
    /// effivgg.onnx and config.json) instead of the shipped model.
    #[arg(long, value_name = "DIR")]
    pub features_run: Option<PathBuf>,
    /// Also write a recording for the Rerun viewer (map cloud,
    /// trajectories, cameras with their pictures, errors); needs skyloc
    /// built with `--features rerun`.
    #[arg(long, value_name = "RRD")]
    pub rerun: Option<PathBuf>,
    /// Inference backend for the retrieval model: tract or onnxruntime.
    #[arg(long, default_value = "tract")]
    pub backend: String,
    /// Inference threads (0 = the backend's default).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

/// What the report is assembled into.
struct Out {
    doc: Document,
    json: serde_json::Map<String, Value>,
    dir: PathBuf,
}

impl Out {
    /// Writes a figure file under `figures/` and returns its figure.
    fn svg(&self, name: &str, svg: &str, caption: &str) -> anyhow::Result<Figure> {
        write_bytes_atomic(&self.dir.join(FIGURES).join(name), svg.as_bytes())?;
        Ok(Figure {
            path: format!("{FIGURES}/{name}"),
            caption: caption.to_owned(),
        })
    }

    fn png(&self, name: &str, img: &image::RgbImage, caption: &str) -> anyhow::Result<Figure> {
        figures::write_png(img, &self.dir.join(FIGURES).join(name))?;
        Ok(Figure {
            path: format!("{FIGURES}/{name}"),
            caption: caption.to_owned(),
        })
    }
}

fn pct(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.2}%")
    } else {
        "-".into()
    }
}

fn metres(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.2}m")
    } else {
        "-".into()
    }
}

fn num(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "-".into()
    }
}

/// Runs `skyloc report`.
pub fn run(args: ReportArgs) -> anyhow::Result<()> {
    if args.rerun.is_some() && !cfg!(feature = "rerun") {
        return Err(bad(
            "--rerun: this skyloc was built without the rerun feature (cargo build --release --features rerun)",
        ));
    }
    std::fs::create_dir_all(args.out.join(FIGURES))
        .with_context(|| format!("creating {}", args.out.display()))?;
    let (flight, samples) = load_flight(&args.flight)?;
    let tiles_path = args.map.join(skyloc_features::data::TILES_JSON);
    let tiles = TileIndex::read_json(&tiles_path)?;
    let mut out = Out {
        doc: Document::new(&args.title),
        json: serde_json::Map::new(),
        dir: args.out.clone(),
    };
    out.doc.paragraph(format!(
        "Flight {} ({} frames), map {} ({} tiles). Poses are world-to-camera; positions are camera centres in the flight's world frame (x east, y north, z up, metres); rotation errors are geodesic angles (docs/CONVENTIONS.md).",
        args.flight.display(),
        samples.len(),
        args.map.display(),
        tiles.tiles.len()
    ));
    out.json.insert(
        "inputs".into(),
        json!({"flight": args.flight, "map": args.map, "frames": samples.len(), "tiles": tiles.tiles.len()}),
    );
    if !args.no_retrieval {
        retrieval_section(&args, &samples, &mut out)?;
    }
    if !args.localize.is_empty() {
        localisation_section(&args, &flight, &samples, &tiles, &mut out)?;
    }
    if let Some(dir) = &args.enhanced {
        enhancement_section(&args, dir, &samples, &mut out)?;
    }
    #[cfg(feature = "rerun")]
    if let Some(rrd) = &args.rerun {
        let runs = args
            .localize
            .iter()
            .map(|p| read_run(p, &samples).map(|r| (r.label, r.fine)))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let path = crate::report_rerun::write(rrd, &args.flight, &flight, &samples, &runs)?;
        println!(
            "rerun recording: {} (open with `rerun {}`)",
            path.display(),
            path.display()
        );
    }
    let md = out.doc.to_markdown()?;
    let html = out.doc.to_html()?;
    write_bytes_atomic(&args.out.join("report.md"), md.as_bytes())?;
    write_bytes_atomic(&args.out.join("report.html"), html.as_bytes())?;
    let mut js = serde_json::to_string_pretty(&Value::Object(out.json))?;
    js.push('\n');
    write_bytes_atomic(&args.out.join("report.json"), js.as_bytes())?;
    println!(
        "report: {} (with report.md, report.json and {}/)",
        args.out.join("report.html").display(),
        FIGURES
    );
    Ok(())
}

// ---------------------------------------------------------------- retrieval

/// One evaluated method on one test split.
struct Scored {
    setting: &'static str,
    method: &'static str,
    /// MMGEO's modality column (query -> gallery).
    modality: &'static str,
    /// Drawn in the curves (day queries only: the night rows are in the
    /// table).
    curve: bool,
    metrics: RetrievalMetrics,
}

fn retrieval_section(
    args: &ReportArgs,
    samples: &[PoseSample],
    out: &mut Out,
) -> anyhow::Result<()> {
    let opts = crate::enhance::infer_options(&args.backend, args.threads)?;
    let crate::embed::RetrievalModel {
        model, size, label, ..
    } = crate::embed::retrieval_model(args.features_run.as_deref(), &opts)?;
    let norm = model
        .contract()
        .input_normalisation()
        .cloned()
        .ok_or_else(|| bad("the shipped EffiVGG contract has no input normalisation"))?;
    let data = RetrievalData::load_gallery(&args.map, size, &norm)?;
    eprintln!("retrieval: embedding {} tiles", data.tiles.len());
    let (gallery, dim) = embed_stack(&model, &data.tile_images)?;
    let (pix_gallery, pix_dim) = thumbnail_descriptors(&data.tile_images);
    let eval_dir = args.out.join("retrieval");
    let mut scored = Vec::new();
    let mut example: Option<(PathBuf, Vec<f32>, Split)> = None;
    let mut settings: Vec<(&'static str, PathBuf)> = vec![
        ("Cross-Area", args.map.join(CROSS_TEST_JSON)),
        ("Same-Area", args.map.join(SAME_TEST_JSON)),
    ];
    if args.all_queries {
        settings.push(("All queries", all_pairs(&args.map, &eval_dir)?));
    }
    for (setting, json_path) in settings {
        if !json_path.exists() {
            continue;
        }
        let split = data.read_split(&json_path, &norm)?;
        if split.queries.is_empty() {
            continue;
        }
        eprintln!("retrieval: {setting}, {} queries", split.queries.len());
        let tag = setting.to_lowercase();
        let (q, _) = embed_stack(&model, &split.images)?;
        let r = score_report(
            "EffiVGG",
            &data,
            &split,
            &q,
            &gallery,
            dim,
            &eval_dir.join(&tag),
        )?;
        scored.push(Scored {
            setting,
            method: label,
            modality: "I->I",
            curve: true,
            metrics: r.all,
        });
        let (pq, _) = thumbnail_descriptors(&split.images);
        let r = score_report(
            "raw pixels",
            &data,
            &split,
            &pq,
            &pix_gallery,
            pix_dim,
            &eval_dir.join(format!("{tag}-pixels")),
        )?;
        scored.push(Scored {
            setting,
            method: "raw pixels 16x16",
            modality: "I->I",
            curve: true,
            metrics: r.all,
        });
        // The same queries at night, raw and through the shipped enhancer.
        for (method, paths) in night_queries(args, samples, &split)? {
            let images = load_stack(&paths, size, &norm)?;
            let night = Split {
                pairs_json: split.pairs_json.clone(),
                queries: split.queries.clone(),
                images,
                paths,
            };
            let (qn, _) = embed_stack(&model, &night.images)?;
            let dir = eval_dir.join(format!("{tag}-{}", method.replace([' ', ','], "-")));
            let r = score_report("EffiVGG", &data, &night, &qn, &gallery, dim, &dir)?;
            scored.push(Scored {
                setting,
                method,
                modality: "I(night)->I",
                curve: false,
                metrics: r.all,
            });
        }
        // The strips show the last split evaluated (same-area when present:
        // its queries fly over tiles the model has seen).
        example = Some((json_path, q, split));
    }
    if scored.is_empty() {
        out.doc.heading(1, "Retrieval");
        out.doc.paragraph(format!(
            "No test pairs in {} ({CROSS_TEST_JSON}, {SAME_TEST_JSON}): retrieval not evaluated.",
            args.map.display()
        ));
        return Ok(());
    }
    out.doc.heading(1, "Retrieval (drone -> satellite)");
    let settings: Vec<&str> = {
        let mut v: Vec<&str> = scored.iter().map(|s| s.setting).collect();
        v.dedup();
        v
    };
    let methods: Vec<&str> = {
        let mut v: Vec<&str> = Vec::new();
        for s in &scored {
            if !v.contains(&s.method) {
                v.push(s.method);
            }
        }
        v
    };
    let cols = ["R@1", "R@5", "AP", "SDM@3", "Dis@1"];
    let mut table = Table {
        caption: "MMGEO table 2 layout: R@K, AP and SDM@3 in percent (higher is better), Dis@1 in metres (lower is better)".into(),
        groups: vec![(String::new(), 2)],
        header: vec!["Method".into(), "Modality".into()],
        rows: Vec::new(),
    };
    for s in &settings {
        let q = scored
            .iter()
            .find(|x| x.setting == *s)
            .map_or(0, |x| x.metrics.queries);
        table
            .groups
            .push((format!("{s} ({q} queries)"), cols.len()));
        table.header.extend(cols.iter().map(|c| c.to_string()));
    }
    let mut js = BTreeMap::new();
    for m in &methods {
        let modality = scored
            .iter()
            .find(|x| x.method == *m)
            .map_or("I->I", |x| x.modality);
        let mut row = vec![m.to_string(), modality.to_string()];
        for s in &settings {
            match scored.iter().find(|x| x.setting == *s && x.method == *m) {
                Some(x) => {
                    let r = RetrievalRow::from_metrics(m, &x.metrics);
                    row.extend([
                        pct(r.r1),
                        pct(r.r5),
                        pct(r.ap),
                        pct(SDM_PERCENT * r.sdm3),
                        metres(r.dis1),
                    ]);
                    js.insert(format!("{s}/{m}"), serde_json::to_value(&r)?);
                }
                None => row.extend(cols.iter().map(|_| "-".to_string())),
            }
        }
        table.rows.push(row);
    }
    out.doc.table(table);
    if scored.iter().any(|s| !s.curve) {
        out.doc.paragraph(format!(
            "Night rows: the same test queries in the flight's '{}' variant, as captured and through the shipped low-light enhancer, against the same day-time tiles.",
            args.variant
        ));
    }
    out.json
        .insert("retrieval".into(), serde_json::to_value(js)?);
    // Curves.
    let series = |f: &dyn Fn(&RetrievalMetrics) -> Vec<[f64; 2]>| -> Vec<Series> {
        scored
            .iter()
            .filter(|s| s.curve)
            .map(|s| Series {
                name: format!("{} {}", s.setting, short(s.method)),
                points: f(&s.metrics),
            })
            .collect()
    };
    let recall = LinePlot {
        title: "Recall@K".into(),
        x_label: "K".into(),
        y_label: "Recall@K (%)".into(),
        y_range: Some([0.0, 100.0]),
        steps: false,
        series: series(&|m| m.recall.iter().map(|a| [a.k as f64, a.value]).collect()),
    };
    let acc = LinePlot {
        title: "Accuracy vs distance (top-1 tile centre within t)".into(),
        x_label: "t (m)".into(),
        y_label: "queries (%)".into(),
        y_range: Some([0.0, 100.0]),
        steps: false,
        series: series(&|m| {
            m.spatial.as_ref().map_or_else(Vec::new, |s| {
                s.accuracy_vs_distance
                    .iter()
                    .map(|p| [p.threshold, p.percent])
                    .collect()
            })
        }),
    };
    let f1 = out.svg(
        "recall_at_k.svg",
        &recall.to_svg(),
        "Recall@K of every method and split",
    )?;
    let f2 = out.svg(
        "accuracy_vs_distance.svg",
        &acc.to_svg(),
        "Share of queries whose top-1 tile centre lies within t metres of the drone",
    )?;
    out.doc.figures(vec![f1, f2]);
    if let Some((json_path, q, split)) = example {
        strips(args, out, &data, &gallery, dim, &json_path, &q, &split)?;
    }
    Ok(())
}

/// EffiVGG on night queries.
const NIGHT: &str = "EffiVGG, night queries";
/// EffiVGG on enhanced night queries.
const NIGHT_ENHANCED: &str = "EffiVGG, night queries + enhancer";

/// The night variants of `split`'s query frames (matched to flight frames
/// by file stem), and their enhanced versions when `--enhanced` holds
/// them all; empty when some query has no night variant.
fn night_queries(
    args: &ReportArgs,
    samples: &[PoseSample],
    split: &Split,
) -> anyhow::Result<Vec<(&'static str, Vec<PathBuf>)>> {
    let night_of: BTreeMap<&str, &Path> = samples
        .iter()
        .filter_map(|s| {
            let v = s.variants.iter().find(|(k, _)| *k == args.variant)?;
            Some((s.name.as_str(), v.1.as_path()))
        })
        .collect();
    let stem = |n: &str| {
        Path::new(n)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
    };
    let night: Option<Vec<PathBuf>> = split
        .queries
        .iter()
        .map(|q| stem(&q.name).and_then(|s| night_of.get(s.as_str()).map(|p| p.to_path_buf())))
        .collect();
    let Some(night) = night else {
        return Ok(Vec::new());
    };
    let mut out = Vec::new();
    if let Some(dir) = &args.enhanced {
        let enhanced = images_by_stem(dir)?;
        let e: Option<Vec<PathBuf>> = night
            .iter()
            .map(|p| {
                p.file_stem()
                    .and_then(|s| enhanced.get(s.to_string_lossy().as_ref()).cloned())
            })
            .collect();
        if let Some(e) = e {
            out.push((NIGHT_ENHANCED, e));
        }
    }
    out.insert(0, (NIGHT, night));
    Ok(out)
}

/// The pictures of a folder by file stem.
fn images_by_stem(dir: &Path) -> anyhow::Result<BTreeMap<String, PathBuf>> {
    Ok(crate::enhance::images_in(dir)?
        .into_iter()
        .filter_map(|p| {
            let stem = p.file_stem()?.to_string_lossy().into_owned();
            Some((stem, p))
        })
        .collect())
}

/// The union of the same-area train and test pair files (every drone
/// image once), for a model that never saw this dataset: all its queries
/// are held out. Written under `dir`; returns its path.
fn all_pairs(map: &Path, dir: &Path) -> anyhow::Result<PathBuf> {
    let mut all: Vec<Value> = Vec::new();
    let mut seen = std::collections::BTreeSet::new();
    for file in [SAME_TRAIN_JSON, SAME_TEST_JSON] {
        let path = map.join(file);
        if !path.exists() {
            continue;
        }
        let text = skyloc_core::fsutil::read_regular_to_string(&path)
            .map_err(|e| bad(format!("{}: {e}", path.display())))?;
        let records: Vec<Value> =
            serde_json::from_str(&text).map_err(|e| bad(format!("{}: {e}", path.display())))?;
        for r in records {
            let name = r["drone_img_name"].as_str().unwrap_or_default().to_owned();
            if seen.insert(name) {
                all.push(r);
            }
        }
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let out = dir.join("all-queries-drone2sate.json");
    write_bytes_atomic(&out, &serde_json::to_vec_pretty(&all)?)?;
    Ok(out)
}

fn short(method: &str) -> &str {
    method.split(' ').next().unwrap_or(method)
}

#[allow(clippy::too_many_arguments)]
fn strips(
    args: &ReportArgs,
    out: &mut Out,
    data: &RetrievalData,
    gallery: &[f32],
    dim: usize,
    json_path: &Path,
    q: &[f32],
    split: &Split,
) -> anyhow::Result<()> {
    let n = split.queries.len();
    let shown = args.examples.min(n);
    if shown == 0 {
        return Ok(());
    }
    let records = skyloc_dataset::gta::read_pairs(json_path)?;
    // Evenly spaced queries, in file order.
    let picks: Vec<usize> = (0..shown).map(|i| i * n / shown).collect();
    let qt = Tensor::new(
        vec![picks.len(), dim],
        picks
            .iter()
            .flat_map(|&i| q[i * dim..(i + 1) * dim].iter().copied())
            .collect(),
    )?;
    let gt = Tensor::new(vec![data.tiles.len(), dim], gallery.to_vec())?;
    let hits = top_k(&qt, &gt, STRIP_K)?;
    let mut rows = Vec::new();
    let mut listed = Vec::new();
    for (&i, h) in picks.iter().zip(&hits) {
        let query = &split.queries[i];
        let rec = records
            .iter()
            .find(|r| r.drone_img_name == query.name)
            .ok_or_else(|| {
                bad(format!(
                    "{}: no record for {}",
                    json_path.display(),
                    query.name
                ))
            })?;
        let path = args.map.join(&rec.drone_img_dir).join(&rec.drone_img_name);
        let mut row = vec![(figures::read_rgb(&path)?, Mark::Query)];
        let mut marks = Vec::new();
        for hit in h {
            let mark = if query.positives.iter().any(|p| p.0 == hit.index) {
                Mark::Positive
            } else if query.linked.contains(&hit.index) {
                Mark::SemiPositive
            } else {
                Mark::Wrong
            };
            let tile = args
                .map
                .join(skyloc_features::data::SATELLITE_DIR)
                .join(&data.tiles[hit.index]);
            row.push((figures::read_rgb(&tile)?, mark));
            marks.push(json!({"tile": data.tiles[hit.index], "score": hit.score, "mark": format!("{mark:?}")}));
        }
        rows.push(row);
        listed.push(json!({"query": query.name, "top": marks}));
    }
    let grid = figures::grid(&rows, [CELL_PX, CELL_PX])?;
    let fig = out.png(
        "retrieval_top5.png",
        &grid,
        "Queries (blue) and their top-5 tiles by EffiVGG: green = positive (IoU > 0.39), orange = semi-positive, red = wrong",
    )?;
    out.doc.figures(vec![fig]);
    out.json
        .insert("retrieval_examples".into(), Value::Array(listed));
    Ok(())
}

// ------------------------------------------------------------ localisation

/// A `skyloc localize` report, as far as the report reads it.
#[derive(Debug, Deserialize)]
struct LocalizeReport {
    frames_detail: Vec<FrameDetail>,
    #[serde(default)]
    evaluation: Option<PoseRow>,
    #[serde(default)]
    mean_ms_without_icp: f64,
    #[serde(default)]
    mean_icp_s: f64,
}

#[derive(Debug, Deserialize)]
struct FrameDetail {
    name: String,
    #[serde(default)]
    pose: Option<PoseRecord>,
    #[serde(default)]
    coarse: Option<PoseRecord>,
    #[serde(default)]
    icp: Option<IcpDetail>,
}

#[derive(Debug, Deserialize)]
struct IcpDetail {
    accepted: bool,
}

/// The inputs the ICP pictures read.
struct Ctx<'a> {
    args: &'a ReportArgs,
    flight: &'a skyloc_io::flight::Flight,
    samples: &'a [PoseSample],
    tiles: &'a TileIndex,
}

/// One run, aligned with the flight's frames.
struct Run {
    label: String,
    row: PoseRow,
    fine: Vec<Option<Pose>>,
    coarse: Vec<Option<Pose>>,
    icp_ran: usize,
    icp_accepted: usize,
    ms: f64,
    icp_s: f64,
}

fn read_run(path: &Path, samples: &[PoseSample]) -> anyhow::Result<Run> {
    let text = skyloc_core::fsutil::read_regular_to_string(path)
        .map_err(|e| bad(format!("{}: {e}", path.display())))?;
    let rep: LocalizeReport =
        serde_json::from_str(&text).map_err(|e| bad(format!("{}: {e}", path.display())))?;
    let row = rep.evaluation.ok_or_else(|| {
        bad(format!(
            "{}: no evaluation (localise a flight folder to get one)",
            path.display()
        ))
    })?;
    let by_name: BTreeMap<&str, &FrameDetail> = rep
        .frames_detail
        .iter()
        .map(|f| (f.name.as_str(), f))
        .collect();
    let pose = |r: &Option<PoseRecord>| -> anyhow::Result<Option<Pose>> {
        r.as_ref()
            .map(|p| {
                p.pose()
                    .map_err(|e| bad(format!("{}: {e}", path.display())))
            })
            .transpose()
    };
    let mut fine = Vec::with_capacity(samples.len());
    let mut coarse = Vec::with_capacity(samples.len());
    for s in samples {
        let f = by_name.get(s.name.as_str()).ok_or_else(|| {
            bad(format!(
                "{}: frame {} of the flight is missing (a report of another flight?)",
                path.display(),
                s.name
            ))
        })?;
        fine.push(pose(&f.pose)?);
        coarse.push(pose(&f.coarse)?);
    }
    let icp: Vec<&IcpDetail> = rep
        .frames_detail
        .iter()
        .filter_map(|f| f.icp.as_ref())
        .collect();
    Ok(Run {
        label: format!("{} ({})", row.method, row.condition),
        icp_ran: icp.len(),
        icp_accepted: icp.iter().filter(|i| i.accepted).count(),
        row,
        fine,
        coarse,
        ms: rep.mean_ms_without_icp,
        icp_s: rep.mean_icp_s,
    })
}

fn position_errors(gt: &[Pose], est: &[Option<Pose>]) -> Vec<f64> {
    pose_errors_indexed(gt, est)
        .iter()
        .map(|e| e.position_m)
        .collect()
}

fn localisation_section(
    args: &ReportArgs,
    flight: &skyloc_io::flight::Flight,
    samples: &[PoseSample],
    tiles: &TileIndex,
    out: &mut Out,
) -> anyhow::Result<()> {
    eprintln!("localisation: {} run(s)", args.localize.len());
    let runs = args
        .localize
        .iter()
        .map(|p| read_run(p, samples))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let gt: Vec<Pose> = samples.iter().map(|s| s.pose).collect();
    out.doc.heading(1, "Localisation (6-DoF)");
    // LumiLoc table 2: methods x conditions, RMSE / max / std.
    let mut conditions: Vec<&str> = Vec::new();
    let mut methods: Vec<&str> = Vec::new();
    for r in &runs {
        if !conditions.contains(&r.row.condition.as_str()) {
            conditions.push(&r.row.condition);
        }
        if !methods.contains(&r.row.method.as_str()) {
            methods.push(&r.row.method);
        }
    }
    let mut lumi = Table {
        caption: "LumiLoc table 2 layout: position error (m) per lighting condition".into(),
        groups: vec![(String::new(), 1)],
        header: vec!["Method".into()],
        rows: Vec::new(),
    };
    for c in &conditions {
        lumi.groups.push((c.to_string(), 3));
        lumi.header.extend(["RMSE", "max", "std"].map(String::from));
    }
    for m in &methods {
        let mut row = vec![m.to_string()];
        for c in &conditions {
            match runs
                .iter()
                .find(|r| r.row.method == *m && r.row.condition == *c)
            {
                Some(r) => row.extend([
                    num(r.row.rmse_m, 2),
                    num(r.row.max_m, 2),
                    num(r.row.std_m, 2),
                ]),
                None => row.extend(["-", "-", "-"].map(String::from)),
            }
        }
        lumi.rows.push(row);
    }
    out.doc.table(lumi);
    // 6-DoF thresholds.
    let mut thr = Table {
        caption: "6-DoF threshold accuracy: percent of all frames within both limits (failures count as misses)".into(),
        groups: Vec::new(),
        header: ["Method", "condition", "localised", "median m", "median deg", "ms/frame", "ICP s/frame"]
            .map(String::from)
            .to_vec(),
        rows: Vec::new(),
    };
    thr.header.extend(
        UAV_THRESHOLDS
            .iter()
            .map(|(m, d)| format!("{m} m, {d} deg")),
    );
    for r in &runs {
        let mut row = vec![
            r.row.method.clone(),
            r.row.condition.clone(),
            format!("{}/{}", r.row.localised, r.row.frames),
            num(r.row.median_m, 2),
            num(r.row.median_rot_deg, 2),
            num(r.ms, 1),
            if r.icp_ran > 0 {
                num(r.icp_s, 3)
            } else {
                "-".into()
            },
        ];
        row.extend(r.row.accuracy.iter().map(|a| format!("{a:.1}%")));
        row.resize(thr.header.len(), "-".into());
        thr.rows.push(row);
    }
    out.doc.table(thr);
    out.json.insert(
        "localisation".into(),
        serde_json::to_value(runs.iter().map(|r| &r.row).collect::<Vec<_>>())?,
    );
    // Error CDFs (log10 metres: the runs span centimetres to kilometres).
    let cdf = LinePlot {
        title: "Position error CDF".into(),
        x_label: "log10 position error (0 = 1 m, 1 = 10 m, 2 = 100 m)".into(),
        y_label: "frames (%)".into(),
        y_range: Some([0.0, 100.0]),
        steps: true,
        series: runs
            .iter()
            .map(|r| {
                let e: Vec<f64> = position_errors(&gt, &r.fine)
                    .iter()
                    .map(|v| v.max(ERROR_FLOOR_M).log10())
                    .collect();
                Series {
                    name: short_label(&r.row),
                    points: cdf_points(&e, gt.len()),
                }
            })
            .collect(),
    };
    let f = out.svg(
        "error_cdf.svg",
        &cdf.to_svg(),
        "Cumulative share of frames by position error (frames not localised never count)",
    )?;
    out.doc.figures(vec![f]);
    // Trajectories over the map.
    let background = map_picture(&args.map, tiles, &out.dir.join(FIGURES))?;
    let centre_loc = |p: &Pose| {
        let c = p.camera_center();
        tiles.loc_from_map([c[0], c[1]])
    };
    let truth: Vec<[f64; 2]> = gt.iter().map(centre_loc).collect();
    let mut figs = Vec::new();
    for (i, r) in runs.iter().enumerate() {
        let est: Vec<[f64; 2]> = r
            .fine
            .iter()
            .map(|p| p.as_ref().map_or([f64::NAN; 2], centre_loc))
            .collect();
        let plot = estimate_track_plot(&r.label, background.clone(), Some(truth.clone()), est);
        figs.push(out.svg(
            &format!("track_{i}.svg"),
            &plot.to_svg()?,
            &format!(
                "{}: ground truth (white), estimates (red), errors (yellow)",
                r.label
            ),
        )?);
    }
    out.doc.figures(figs);
    icp_section(
        &Ctx {
            args,
            flight,
            samples,
            tiles,
        },
        &runs,
        &gt,
        out,
    )
}

/// The trajectory plot of one run: its estimated camera centres (NaN for
/// frames not localised) over `background`, and with `truth` the true
/// centres (white) joined to the estimates by error segments.
pub(crate) fn estimate_track_plot(
    title: &str,
    background: Option<Background>,
    truth: Option<Vec<[f64; 2]>>,
    estimates: Vec<[f64; 2]>,
) -> TrackPlot {
    let estimate = Track {
        name: "estimate".into(),
        points: estimates,
        line: false,
    };
    let (tracks, error_segments) = match truth {
        Some(points) => (
            vec![
                Track {
                    name: "ground truth".into(),
                    points,
                    line: false,
                },
                estimate,
            ],
            Some((0, 1)),
        ),
        None => (vec![estimate], None),
    };
    TrackPlot {
        title: title.to_owned(),
        background,
        tracks,
        error_segments,
        extent: None,
    }
}

/// A legend-sized name of a run: "full + ICP, night".
fn short_label(row: &PoseRow) -> String {
    let m = row
        .method
        .replace("enhance + retrieval + views + regression", "full")
        .replace(
            "enhance + retrieval + regression in tile",
            "full (no views)",
        )
        .replace("enhance + retrieval", "retrieval");
    format!("{m}, {}", row.condition)
}

fn icp_section(ctx: &Ctx<'_>, runs: &[Run], gt: &[Pose], out: &mut Out) -> anyhow::Result<()> {
    let with_icp: Vec<&Run> = runs.iter().filter(|r| r.icp_ran > 0).collect();
    if with_icp.is_empty() {
        return Ok(());
    }
    out.doc.heading(2, "ICP refinement: before and after");
    let mut t = Table {
        caption:
            "Point-to-plane ICP of each frame's depth against the DSM cloud (coarse = before ICP)"
                .into(),
        groups: vec![
            (String::new(), 3),
            ("before ICP".into(), 2),
            ("after ICP".into(), 2),
        ],
        header: [
            "Run", "ICP ran", "accepted", "RMSE m", "median m", "RMSE m", "median m",
        ]
        .map(String::from)
        .to_vec(),
        rows: Vec::new(),
    };
    let mut series = Vec::new();
    let mut js = Vec::new();
    for r in &with_icp {
        let before = position_errors(gt, &r.coarse);
        let after = position_errors(gt, &r.fine);
        let sb = finite_stats(&before);
        let sa = finite_stats(&after);
        t.rows.push(vec![
            r.label.clone(),
            format!("{}/{}", r.icp_ran, gt.len()),
            r.icp_accepted.to_string(),
            num(sb.0, 2),
            num(sb.1, 2),
            num(sa.0, 2),
            num(sa.1, 2),
        ]);
        js.push(json!({"run": r.label, "icp_ran": r.icp_ran, "accepted": r.icp_accepted,
            "rmse_before_m": sb.0, "median_before_m": sb.1, "rmse_after_m": sa.0, "median_after_m": sa.1}));
        let log =
            |v: &[f64]| -> Vec<f64> { v.iter().map(|x| x.max(ERROR_FLOOR_M).log10()).collect() };
        series.push(Series {
            name: format!("{} before", short_label(&r.row)),
            points: cdf_points(&log(&before), gt.len()),
        });
        series.push(Series {
            name: format!("{} after", short_label(&r.row)),
            points: cdf_points(&log(&after), gt.len()),
        });
    }
    out.doc.table(t);
    out.json.insert("icp".into(), Value::Array(js));
    let plot = LinePlot {
        title: "Position error before / after ICP".into(),
        x_label: "log10 position error (0 = 1 m, 1 = 10 m, 2 = 100 m)".into(),
        y_label: "frames (%)".into(),
        y_range: Some([0.0, 100.0]),
        steps: true,
        series,
    };
    let f = out.svg(
        "icp_before_after.svg",
        &plot.to_svg(),
        "Error CDF of the coarse pose and of the ICP-refined pose",
    )?;
    out.doc.figures(vec![f]);
    let mut pics = Vec::new();
    for (k, r) in with_icp.iter().enumerate() {
        if let Some(f) = icp_picture(ctx, r, gt, out, &format!("icp_frame_{k}.png"))? {
            pics.push(f);
        }
    }
    out.doc.figures(pics);
    Ok(())
}

/// `(RMSE, median)` of the finite values (NaN when none), by
/// `skyloc_metrics::stats::error_stats`.
fn finite_stats(v: &[f64]) -> (f64, f64) {
    let f: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    skyloc_metrics::stats::error_stats(&f).map_or((f64::NAN, f64::NAN), |s| (s.rmse, s.median))
}

/// The tiles of `zoom` (meeting `extent` when given) with their loc
/// rectangles.
fn placed_tiles(
    map: &Path,
    tiles: &TileIndex,
    zoom: u32,
    extent: Option<[f64; 4]>,
) -> anyhow::Result<Vec<PlacedTile>> {
    let dir = map.join(skyloc_features::data::SATELLITE_DIR);
    let mut placed = Vec::new();
    for t in tiles.tiles.iter().filter(|t| t.zoom == zoom) {
        let a = tiles.loc_from_map(t.bounds[0]);
        let b = tiles.loc_from_map(t.bounds[1]);
        let r = [
            a[0].min(b[0]),
            a[1].min(b[1]),
            a[0].max(b[0]),
            a[1].max(b[1]),
        ];
        if let Some(e) = extent
            && (r[2] < e[0] || r[0] > e[2] || r[3] < e[1] || r[1] > e[3])
        {
            continue;
        }
        placed.push(PlacedTile {
            image: figures::read_rgb(&dir.join(&t.name))?,
            bounds: r,
        });
    }
    Ok(placed)
}

/// The ICP picture is drawn when the refined frame is at most this far
/// from the truth, metres.
const ICP_PICTURE_MAX_ERROR_M: f64 = 25.0;
/// Side of the ICP picture crops, pixels.
const ICP_CROP_PX: f64 = 480.0;
/// Depth pixels used per side step in the ICP picture.
const ICP_DEPTH_STRIDE: usize = 2;
/// Weight of the frame's colour over the map in the ICP picture.
const ICP_FRAME_ALPHA: f64 = 0.6;
/// Margin around the frame's footprint in the ICP picture (fraction).
const ICP_MARGIN: f64 = 0.15;

/// One frame of a run with ICP: its pixels placed on the map (finest
/// tiles) through the depth with the coarse pose and with the refined
/// pose, side by side. The frame is the one ICP improved most; none when
/// it still ends more than [`ICP_PICTURE_MAX_ERROR_M`] from the truth.
fn icp_picture(
    ctx: &Ctx<'_>,
    run: &Run,
    gt: &[Pose],
    out: &Out,
    name: &str,
) -> anyhow::Result<Option<Figure>> {
    let (args, flight, samples, tiles) = (ctx.args, ctx.flight, ctx.samples, ctx.tiles);
    let before = position_errors(gt, &run.coarse);
    let after = position_errors(gt, &run.fine);
    let gain = |i: usize| before[i] - after[i];
    let best = (0..samples.len())
        .filter(|&i| gain(i).is_finite() && samples[i].depth.is_some())
        .max_by(|&a, &b| gain(a).total_cmp(&gain(b)));
    let (Some(i), Some(zoom)) = (best, tiles.tiles.iter().map(|t| t.zoom).max()) else {
        return Ok(None);
    };
    let (Some(coarse), Some(fine), Some(depth_path)) =
        (&run.coarse[i], &run.fine[i], &samples[i].depth)
    else {
        return Ok(None);
    };
    // Far from the truth, a crop around the estimate shows the wrong place.
    if gain(i) <= 0.0 || after[i] > ICP_PICTURE_MAX_ERROR_M {
        return Ok(None);
    }
    let depth = skyloc_io::raster::read_f32(depth_path)?;
    let k = flight.intrinsics(&flight.frames[i])?;
    let img = figures::read_rgb(&samples[i].image)?;
    let (inv_b, inv_a) = (coarse.inverse(), fine.inverse());
    let sx = f64::from(k.width) / depth.width as f64;
    let sy = f64::from(k.height) / depth.height as f64;
    // (loc before, loc after, colour) per sampled depth pixel.
    let mut pts = Vec::new();
    for row in (0..depth.height).step_by(ICP_DEPTH_STRIDE) {
        for col in (0..depth.width).step_by(ICP_DEPTH_STRIDE) {
            let z = f64::from(depth.data[(row * depth.width + col) * depth.bands]);
            if !(z.is_finite() && z > 0.0) {
                continue;
            }
            let (u, v) = ((col as f64 + 0.5) * sx, (row as f64 + 0.5) * sy);
            let ray = k.unproject([u, v]);
            let p = [ray[0] * z / ray[2], ray[1] * z / ray[2], z];
            let (wb, wa) = (inv_b.transform_point(p), inv_a.transform_point(p));
            let px = (u as u32).min(img.width().saturating_sub(1));
            let py = (v as u32).min(img.height().saturating_sub(1));
            pts.push((
                tiles.loc_from_map([wb[0], wb[1]]),
                tiles.loc_from_map([wa[0], wa[1]]),
                img.get_pixel(px, py).0,
            ));
        }
    }
    if pts.is_empty() {
        return Ok(None);
    }
    let Some(e) = figures::union_extent(
        pts.iter()
            .flat_map(|(b, a, _)| [b, a])
            .map(|q| [q[0], q[1], q[0], q[1]]),
    ) else {
        return Ok(None);
    };
    let side = (e[2] - e[0]).max(e[3] - e[1]) * (1.0 + 2.0 * ICP_MARGIN);
    let (cx, cy) = (0.5 * (e[0] + e[2]), 0.5 * (e[1] + e[3]));
    let ext = [
        cx - side / 2.0,
        cy - side / 2.0,
        cx + side / 2.0,
        cy + side / 2.0,
    ];
    let placed = placed_tiles(&args.map, tiles, zoom, Some(ext))?;
    if placed.is_empty() {
        return Ok(None);
    }
    let scale = ICP_CROP_PX / side;
    let (mosaic, mb) = figures::mosaic(&placed, scale)?;
    let crop_px = ICP_CROP_PX as u32;
    let mut base = image::RgbImage::from_pixel(crop_px, crop_px, image::Rgb([119, 119, 119]));
    image::imageops::replace(
        &mut base,
        &mosaic,
        ((mb[0] - ext[0]) * scale).round() as i64,
        ((mb[1] - ext[1]) * scale).round() as i64,
    );
    let splat = |which: usize| {
        let mut pic = base.clone();
        for (b, a, c) in &pts {
            let q = if which == 0 { b } else { a };
            let (x, y) = ((q[0] - ext[0]) * scale, (q[1] - ext[1]) * scale);
            if x < 0.0 || y < 0.0 || x >= f64::from(crop_px) || y >= f64::from(crop_px) {
                continue;
            }
            let m = pic.get_pixel_mut(x as u32, y as u32);
            for (dst, src) in m.0.iter_mut().zip(c) {
                *dst = (ICP_FRAME_ALPHA * f64::from(*src)
                    + (1.0 - ICP_FRAME_ALPHA) * f64::from(*dst))
                .round() as u8;
            }
        }
        pic
    };
    let grid = figures::grid(
        &[vec![
            (base.clone(), Mark::Plain),
            (splat(0), Mark::Wrong),
            (splat(1), Mark::Positive),
        ]],
        [crop_px, crop_px],
    )?;
    let caption = format!(
        "{} frame {}: the map (left), the frame's pixels placed through its depth with the pose before ICP (middle, {:.1} m off) and after ICP (right, {:.2} m off)",
        run.label, samples[i].name, before[i], after[i]
    );
    Ok(Some(out.png(name, &grid, &caption)?))
}

/// The map picture under the trajectories: the coarsest zoom's tiles
/// stitched, in the loc frame (`figures/map.png`).
/// The map picture under trajectory plots: the coarsest tiles of the map
/// dataset `map` as one mosaic (longest side [`MAP_PX`]), written to
/// `dir/map.png`; `None` for a map without tiles.
pub(crate) fn map_picture(
    map: &Path,
    tiles: &TileIndex,
    dir: &Path,
) -> anyhow::Result<Option<Background>> {
    let Some(zoom) = tiles.tiles.iter().map(|t| t.zoom).min() else {
        return Ok(None);
    };
    let placed = placed_tiles(map, tiles, zoom, None)?;
    let Some(span) = figures::union_extent(placed.iter().map(|p| p.bounds)) else {
        return Ok(None);
    };
    let longest = (span[2] - span[0]).max(span[3] - span[1]);
    let (img, bounds) = figures::mosaic(&placed, MAP_PX / longest)?;
    figures::write_png(&img, &dir.join("map.png"))?;
    Ok(Some(Background {
        href: figures::jpeg_data_uri(&img)?,
        bounds,
    }))
}

// ------------------------------------------------------------- enhancement

fn to_metrics_image(img: &image::RgbImage) -> anyhow::Result<skyloc_metrics::image::Image> {
    let (w, h) = img.dimensions();
    Ok(skyloc_metrics::image::Image::new(
        w as usize,
        h as usize,
        3,
        img.as_raw().iter().map(|&v| f64::from(v)).collect(),
    )?)
}

fn enhancement_section(
    args: &ReportArgs,
    dir: &Path,
    samples: &[PoseSample],
    out: &mut Out,
) -> anyhow::Result<()> {
    let enhanced = images_by_stem(dir)?;
    let mut triples = Vec::new();
    for s in samples {
        let Some(night) = s
            .variants
            .iter()
            .find(|(k, _)| *k == args.variant)
            .map(|v| &v.1)
        else {
            continue;
        };
        let Some(stem) = night.file_stem().map(|x| x.to_string_lossy().into_owned()) else {
            continue;
        };
        if let Some(e) = enhanced.get(&stem) {
            triples.push((s.image.clone(), night.clone(), e.clone()));
        }
    }
    eprintln!("enhancement: {} frames", triples.len());
    out.doc.heading(1, "Low-light enhancement");
    if triples.is_empty() {
        out.doc.paragraph(format!(
            "No enhanced frame in {} matches a '{}' frame of the flight.",
            dir.display(),
            args.variant
        ));
        return Ok(());
    }
    let mut snr = [Vec::new(), Vec::new(), Vec::new()];
    let mut psnr = [Vec::new(), Vec::new()];
    let mut ssim = [Vec::new(), Vec::new()];
    let mut rows = Vec::new();
    let every = (triples.len() / ENHANCE_EXAMPLES).max(1);
    for (i, (day, night, enh)) in triples.iter().enumerate() {
        let imgs = [day, night, enh].map(|p| figures::read_rgb(p));
        let [d, n, e] = imgs;
        let (d, n, e) = (d?, n?, e?);
        if d.dimensions() != n.dimensions() || d.dimensions() != e.dimensions() {
            return Err(bad(format!(
                "{}: {:?} pixels, but the day frame {} has {:?}",
                enh.display(),
                e.dimensions(),
                day.display(),
                d.dimensions()
            )));
        }
        let (md, mn, me) = (
            to_metrics_image(&d)?,
            to_metrics_image(&n)?,
            to_metrics_image(&e)?,
        );
        for (k, m) in [&md, &mn, &me].iter().enumerate() {
            snr[k].push(skyloc_metrics::image::snr_db(m)?);
        }
        for (k, m) in [&mn, &me].iter().enumerate() {
            psnr[k].push(skyloc_metrics::image::psnr(m, &md, PEAK_8BIT)?);
            ssim[k].push(skyloc_metrics::image::ssim(m, &md, PEAK_8BIT)?.luminance);
        }
        if i % every == 0 && rows.len() < ENHANCE_EXAMPLES {
            rows.push(vec![(n, Mark::Plain), (e, Mark::Plain), (d, Mark::Plain)]);
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let t = Table {
        caption: format!(
            "LumiLoc table 1 layout: mean no-reference SNR of {} frames (luminance, 20 log10 mean/std), and full-reference quality against the day frame",
            triples.len()
        ),
        groups: Vec::new(),
        header: ["Images", "SNR dB", "PSNR dB vs day", "SSIM vs day"]
            .map(String::from)
            .to_vec(),
        rows: vec![
            vec![
                "day (noon)".into(),
                num(mean(&snr[0]), 1),
                "-".into(),
                "-".into(),
            ],
            vec![
                format!("{} (evening)", args.variant),
                num(mean(&snr[1]), 1),
                num(mean(&psnr[0]), 2),
                num(mean(&ssim[0]), 3),
            ],
            vec![
                "enhanced".into(),
                num(mean(&snr[2]), 1),
                num(mean(&psnr[1]), 2),
                num(mean(&ssim[1]), 3),
            ],
        ],
    };
    out.doc.table(t);
    out.json.insert(
        "enhancement".into(),
        json!({
            "frames": triples.len(),
            "snr_db": {"day": mean(&snr[0]), "night": mean(&snr[1]), "enhanced": mean(&snr[2])},
            "psnr_db_vs_day": {"night": mean(&psnr[0]), "enhanced": mean(&psnr[1])},
            "ssim_vs_day": {"night": mean(&ssim[0]), "enhanced": mean(&ssim[1])},
        }),
    );
    let grid = figures::grid(&rows, FRAME_CELL_PX)?;
    let f = out.png(
        "enhancement.png",
        &grid,
        "Per row: the night frame, the shipped enhancer's output, the day frame (reference)",
    )?;
    out.doc.blocks.push(Block::Figures(vec![f]));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finite_stats_skip_failures() {
        let (rmse, med) = finite_stats(&[3.0, f64::INFINITY, 4.0]);
        assert!((rmse - (12.5f64).sqrt()).abs() < 1e-12);
        assert!((med - 3.5).abs() < 1e-12);
        assert!(finite_stats(&[f64::INFINITY]).0.is_nan());
    }
}

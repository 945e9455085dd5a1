//! `skyloc dataset`: build GTA-UAV-compatible datasets from flight folders,
//! merge shards, import real surveys.

use anyhow::Context as _;
use clap::{Args, Subcommand, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use skyloc_dataset::build::{
    self, BuildInput, BuildParams, CrossRule, FootprintChoice, Progress, Shard,
};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

#[derive(Debug, Subcommand)]
pub enum DatasetCommand {
    /// Build a dataset from a flight folder (tiles, pairs, clouds, depth,
    /// splits, manifest). Resumable; `--shard i/n` builds one part.
    Build(BuildArgs),
    /// Finish a sharded build: pair, split and write the final files once
    /// every shard has run.
    Merge {
        /// The flight folder the shards were built from.
        flight: PathBuf,
        /// The shared output folder.
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Convert an OpenDroneMap-style survey (images/ with EXIF+XMP, odm/)
    /// into a flight folder pointing at the survey's files.
    ImportOdm {
        /// The survey folder.
        survey: PathBuf,
        /// The flight folder to write (flight.json only).
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Convert a UAV-VisLoc flight folder (CSV, satellite GeoTIFF, range
    /// CSV) into a flight folder.
    ImportVisloc {
        /// The UAV-VisLoc folder of one flight.
        dir: PathBuf,
        /// The flight folder to write (flight.json only).
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Re-pair a published GTA-UAV pair file with other thresholds or zoom
    /// levels (camera and footprint recovered by the published rules).
    Repair {
        /// The published pair JSON.
        pairs: PathBuf,
        /// The output pair JSON.
        #[arg(short, long)]
        output: PathBuf,
        /// The satellite tile folder: only existing tiles are paired
        /// (default: every tile of the published layout).
        #[arg(long)]
        tiles: Option<PathBuf>,
        /// Zoom levels.
        #[arg(long, value_delimiter = ',', default_values_t = skyloc_dataset::gta::GTA_ZOOMS)]
        zooms: Vec<u32>,
        /// Positive IoU threshold (strict).
        #[arg(long, default_value_t = skyloc_dataset::pairing::POSITIVE_IOU)]
        positive_iou: f64,
        /// Semi-positive IoU threshold (strict).
        #[arg(long, default_value_t = skyloc_dataset::pairing::SEMI_IOU)]
        semi_iou: f64,
    },
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum FootprintArg {
    /// Camera rays against the DSM (plane without one).
    Exact,
    /// Camera rays against the plane under the camera.
    Plane,
    /// The GTA-UAV formula (compatibility).
    Gta,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum SchemeArg {
    /// GTA-UAV `{z}_0_{x}_{y}.png` at `--zooms` (automatic without).
    Gta,
    /// UAV-VisLoc `{area}_{z}_{x:03}_{y:03}.png`, every zoom of the
    /// pyramid; pair files hold `[lat, lon]` (`drone_loc_lat_lon`).
    Visloc,
    /// Web Mercator `{z}/{x}/{y}.png` at `--zooms` (needs a UTM or
    /// EPSG:4326 map).
    WebMercator,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum CandidatesArg {
    /// Every tile meeting the footprint (spatial index).
    Index,
    /// The reference's +-6 tile window (compatibility).
    GtaWindow,
}

#[derive(Debug, Args)]
pub struct BuildArgs {
    /// The flight folder (flight.json).
    flight: PathBuf,
    /// The output folder.
    #[arg(short, long)]
    output: PathBuf,
    /// Build only part i of n (0-based), e.g. `--shard 3/32`.
    #[arg(long)]
    shard: Option<String>,
    /// Parameters as JSON (a `BuildParams`, e.g. from a manifest's
    /// "parameters"); the flags below override it.
    #[arg(long)]
    params: Option<PathBuf>,
    /// Tile scheme (default: GTA-UAV).
    #[arg(long, value_enum)]
    scheme: Option<SchemeArg>,
    /// Zoom levels (GTA-UAV and Web Mercator schemes).
    #[arg(long, value_delimiter = ',')]
    zooms: Option<Vec<u32>>,
    /// Area name of UAV-VisLoc tiles (default: the first frame's sequence,
    /// which the UAV-VisLoc importer sets to the area id).
    #[arg(long)]
    area: Option<String>,
    /// Footprint model.
    #[arg(long, value_enum)]
    footprint: Option<FootprintArg>,
    /// Candidate tiles.
    #[arg(long, value_enum)]
    candidates: Option<CandidatesArg>,
    /// Positive IoU threshold (strict).
    #[arg(long)]
    positive_iou: Option<f64>,
    /// Semi-positive IoU threshold (strict).
    #[arg(long)]
    semi_iou: Option<f64>,
    /// Points per frame cloud.
    #[arg(long)]
    points: Option<usize>,
    /// No point clouds (and so no depth maps).
    #[arg(long)]
    no_cloud: bool,
    /// No depth maps.
    #[arg(long)]
    no_depth: bool,
    /// Seed of the same-area split.
    #[arg(long)]
    split_seed: Option<u64>,
    /// Cross-area split: train where loc x < this (default: the map's
    /// centre line).
    #[arg(long)]
    cross_x: Option<f64>,
    /// Do not draw progress bars.
    #[arg(long)]
    quiet: bool,
}

fn params_from(
    args: &BuildArgs,
    flight: &skyloc_io::flight::Flight,
) -> anyhow::Result<BuildParams> {
    let mut p = match &args.params {
        Some(path) => {
            let text = skyloc_core::fsutil::read_regular_to_string(path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            serde_json::from_str(&text).map_err(|e| {
                crate::BadInput(format!("{}: not build parameters: {e}", path.display()))
            })?
        }
        None => BuildParams::default(),
    };
    {
        use skyloc_dataset::tiles::TileScheme;
        let zooms = || args.zooms.clone().unwrap_or_default();
        match args.scheme {
            Some(SchemeArg::Gta) => p.tiles.scheme = TileScheme::Gta { zooms: zooms() },
            Some(SchemeArg::WebMercator) => {
                if args.zooms.as_ref().is_none_or(Vec::is_empty) {
                    return Err(crate::BadInput(
                        "--scheme web-mercator needs --zooms (e.g. --zooms 16,17)".to_owned(),
                    )
                    .into());
                }
                p.tiles.scheme = TileScheme::WebMercator { zooms: zooms() };
            }
            Some(SchemeArg::Visloc) => {
                if args.zooms.is_some() {
                    return Err(crate::BadInput(
                        "--zooms does not apply to --scheme visloc (it cuts every level of the pyramid)"
                            .to_owned(),
                    )
                    .into());
                }
                let area = args
                    .area
                    .clone()
                    .or_else(|| flight.frames.first().and_then(|f| f.sequence.clone()))
                    .ok_or_else(|| {
                        crate::BadInput(
                            "--scheme visloc needs --area (the frames have no sequence name)"
                                .to_owned(),
                        )
                    })?;
                p.tiles.scheme = TileScheme::VisLoc { area };
            }
            None => {
                if let Some(z) = &args.zooms {
                    p.tiles.scheme = TileScheme::Gta { zooms: z.clone() };
                }
            }
        }
        if args.area.is_some() && !matches!(p.tiles.scheme, TileScheme::VisLoc { .. }) {
            return Err(crate::BadInput("--area needs --scheme visloc".to_owned()).into());
        }
    }
    if let Some(f) = args.footprint {
        p.footprint = match f {
            FootprintArg::Exact => FootprintChoice::Exact,
            FootprintArg::Plane => FootprintChoice::Plane,
            FootprintArg::Gta => FootprintChoice::GtaFormula,
        };
    }
    if let Some(c) = args.candidates {
        p.pairing.candidates = match c {
            CandidatesArg::Index => skyloc_dataset::pairing::Candidates::SpatialIndex,
            CandidatesArg::GtaWindow => skyloc_dataset::pairing::Candidates::GtaWindow {
                radius: skyloc_dataset::pairing::GTA_WINDOW_RADIUS,
            },
        };
    }
    if let Some(v) = args.positive_iou {
        p.pairing.positive_iou = v;
    }
    if let Some(v) = args.semi_iou {
        p.pairing.semi_iou = v;
    }
    if let (Some(n), Some(c)) = (args.points, p.cloud.as_mut()) {
        c.sample.n = n;
    }
    if args.no_cloud {
        p.cloud = None;
        p.depth = None;
    }
    if args.no_depth {
        p.depth = None;
    }
    if let Some(s) = args.split_seed {
        p.split.seed = s;
    }
    if let Some(x) = args.cross_x {
        p.split.cross = Some(CrossRule::VerticalLine { x });
    }
    Ok(p)
}

/// A progress reporter drawing one bar per stage on stderr.
struct Bars {
    quiet: bool,
    bar: Mutex<Option<(String, ProgressBar)>>,
}

impl Bars {
    fn new(quiet: bool) -> Self {
        Self {
            quiet,
            bar: Mutex::new(None),
        }
    }

    fn update(&self, p: Progress<'_>) {
        if self.quiet {
            return;
        }
        let Ok(mut guard) = self.bar.lock() else {
            return;
        };
        let fresh = !matches!(guard.as_ref(), Some((stage, _)) if stage == p.stage);
        if fresh {
            if let Some((_, old)) = guard.take() {
                old.finish();
            }
            let bar = ProgressBar::new(p.total as u64);
            if let Ok(style) =
                ProgressStyle::with_template("{msg:>8} [{bar:40}] {pos}/{len} {elapsed_precise}")
            {
                bar.set_style(style.progress_chars("=> "));
            }
            bar.set_message(p.stage.to_owned());
            *guard = Some((p.stage.to_owned(), bar));
        }
        if let Some((_, bar)) = guard.as_ref() {
            bar.set_length(p.total as u64);
            bar.set_position(p.done as u64);
        }
    }

    fn finish(&self) {
        if let Ok(mut guard) = self.bar.lock()
            && let Some((_, bar)) = guard.take()
        {
            bar.finish();
        }
    }
}

fn write_imported(
    flight: &skyloc_io::flight::Flight,
    warnings: &[skyloc_dataset::error::Warning],
    output: &Path,
) -> anyhow::Result<()> {
    for w in warnings {
        eprintln!("warning: {}: {}: {}", w.frame, w.stage, w.message);
    }
    flight.write(output)?;
    eprintln!(
        "wrote {} frames ({} warnings) to {}",
        flight.frames.len(),
        warnings.len(),
        output.join(skyloc_io::flight::FLIGHT_FILE).display()
    );
    Ok(())
}

fn print_report(out: &Path, report: &build::BuildReport) {
    let c = &report.counts;
    eprintln!(
        "frames: {} in, {} skipped, {} paired ({} queries), {} reused",
        c.frames_in, c.frames_skipped, c.frames_paired, c.queries, report.frames_reused
    );
    let tiles: Vec<String> = c
        .tiles_per_zoom
        .iter()
        .map(|(z, n)| format!("z{z}: {n}"))
        .collect();
    eprintln!(
        "tiles: {} ({} skipped); pairs: {} positive, {} semi-positive; clouds {}, depth maps {}",
        tiles.join(", "),
        c.tiles_skipped,
        c.positive_pairs,
        c.semipositive_pairs,
        c.clouds,
        c.depth_maps
    );
    for (file, n) in &c.splits {
        eprintln!("  {file}: {n}");
    }
    if !report.warnings.is_empty() {
        eprintln!(
            "{} warnings (see {}), first: {}: {}: {}",
            report.warnings.len(),
            out.join(build::WARNINGS_FILE).display(),
            report.warnings[0].frame,
            report.warnings[0].stage,
            report.warnings[0].message
        );
    }
}

pub fn run(cmd: DatasetCommand) -> anyhow::Result<()> {
    match cmd {
        DatasetCommand::Build(args) => {
            let input = BuildInput::open(&args.flight)?;
            let params = params_from(&args, &input.flight)?;
            let bars = Bars::new(args.quiet);
            let progress = |p: Progress<'_>| bars.update(p);
            let report = match &args.shard {
                Some(s) => {
                    let shard = Shard::parse(s)?;
                    let r = build::work(&input, &args.output, &params, shard, &progress)?;
                    bars.finish();
                    eprintln!(
                        "shard {}/{} done; run `skyloc dataset merge` after every shard",
                        shard.index, shard.count
                    );
                    r
                }
                None => {
                    let r = build::build(&input, &args.output, &params, &progress)?;
                    bars.finish();
                    r
                }
            };
            print_report(&args.output, &report);
            eprintln!("dataset in {}", args.output.display());
        }
        DatasetCommand::Merge { flight, output } => {
            let input = BuildInput::open(&flight)?;
            let bars = Bars::new(false);
            let report = build::finish(&input, &output, &|p| bars.update(p))?;
            bars.finish();
            print_report(&output, &report);
        }
        DatasetCommand::ImportOdm { survey, output } => {
            let (flight, warnings) = skyloc_dataset::inputs::odm::OdmSurvey::open(
                &survey,
                &skyloc_dataset::inputs::odm::OdmParams::default(),
            )?;
            write_imported(&flight, &warnings, &output)?;
        }
        DatasetCommand::ImportVisloc { dir, output } => {
            let (flight, warnings) = skyloc_dataset::inputs::visloc::VisLocFlight::open(
                &dir,
                &skyloc_dataset::inputs::visloc::VisLocParams::default(),
            )?;
            write_imported(&flight, &warnings, &output)?;
        }
        DatasetCommand::Repair {
            pairs,
            output,
            tiles,
            zooms,
            positive_iou,
            semi_iou,
        } => {
            use skyloc_dataset::{gta, pairing, tiles as tl};
            let records = gta::read_pairs(&pairs)?;
            let mut index = tl::TileIndex::gta_layout(gta::GTA_SATE_LENGTH_PX, &zooms, true)?;
            if let Some(dir) = &tiles {
                index.retain_existing(dir);
            }
            let params = gta::RepairParams {
                pair: pairing::PairParams {
                    positive_iou,
                    semi_iou,
                    candidates: pairing::Candidates::GtaWindow {
                        radius: pairing::GTA_WINDOW_RADIUS,
                    },
                    zooms: Some(zooms.clone()),
                },
            };
            let (out, warnings) = gta::repair_published(&records, &params, &index)?;
            if out.is_empty() {
                return Err(crate::BadInput(format!(
                    "{}: no record kept after re-pairing ({} warnings)",
                    pairs.display(),
                    warnings.len()
                ))
                .into());
            }
            gta::write_pairs(&output, &out)?;
            eprintln!(
                "re-paired {} of {} records into {} ({} warnings)",
                out.len(),
                records.len(),
                output.display(),
                warnings.len()
            );
        }
    }
    Ok(())
}

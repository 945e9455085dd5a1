//! The `skyloc` command-line tool: one binary for every pipeline stage.
//!
//! Exit codes: 0 success, 1 internal failure, 2 bad input or bad usage (one
//! line on stderr naming the file and the problem).

mod dataset;
mod embed;
mod enhance;
mod eval;
mod generate;
mod localize;
mod localize_plots;
mod locate;
mod register;
mod report;
#[cfg(feature = "rerun")]
mod report_rerun;
mod retrieve;
mod sim;
mod train;

use clap::{Parser, Subcommand, ValueEnum};
use skyloc_core::{Classify, ErrorKind};
use skyloc_io::pointcloud::{self, PcdEncoding, PlyEncoding, Precision, WriteOptions};
use std::path::PathBuf;
use std::process::ExitCode;

/// Exit code for bad input (unreadable, malformed or unsupported files, bad
/// arguments), the same code clap uses for usage errors.
const EXIT_BAD_INPUT: u8 = 2;
/// Exit code for failures that are not the input's fault.
const EXIT_FAILURE: u8 = 1;

#[derive(Debug, Parser)]
#[command(
    name = "skyloc",
    version,
    about = "Visual localisation toolkit for drones without GNSS"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Describe a point cloud or raster: kind, count, bounds, CRS.
    Info {
        /// The file (PLY, PCD, LAS, LAZ, XYZ, NPY, GeoTIFF, PNG, JPEG).
        file: PathBuf,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Convert a point cloud between formats (by extension).
    Convert {
        /// Input point cloud.
        input: PathBuf,
        /// Output point cloud (ply, pcd, xyz, npy).
        output: PathBuf,
        /// PLY encoding.
        #[arg(long, value_enum, default_value_t = PlyArg::BinaryLe)]
        ply: PlyArg,
        /// PCD encoding.
        #[arg(long, value_enum, default_value_t = PcdArg::Binary)]
        pcd: PcdArg,
        /// Store positions as f32 instead of f64 (PLY, PCD).
        #[arg(long)]
        f32: bool,
    },
    /// Register a source point cloud to a target (ICP family, Sim(3),
    /// optional global step); writes T.json.
    Register(register::RegisterArgs),
    /// Put two vehicles' maps into one frame and write the merged cloud.
    Merge(register::MergeArgs),
    /// Simulate scenes and drone flights (procedural or real maps).
    #[command(subcommand)]
    Sim(sim::SimCommand),
    /// Build multimodal geo-localisation datasets (GTA-UAV compatible).
    #[command(subcommand)]
    Dataset(dataset::DatasetCommand),
    /// Generate built-in synthetic data (no downloads needed).
    #[command(subcommand)]
    Generate(generate::GenerateCommand),
    /// Evaluate results: retrieval, 6-DoF poses, rig simulation, rankings,
    /// error statistics, image quality (Markdown, --json, --out DIR).
    #[command(subcommand)]
    Eval(eval::EvalCommand),
    /// Enhance low-light images (file or folder -> folder); --evaluate
    /// prints PSNR/SSIM of the model and the baselines.
    Enhance(enhance::EnhanceArgs),
    /// Global descriptors of images with an EffiVGG model (.npy + names).
    Embed(embed::EmbedArgs),
    /// Top-K gallery tiles per query from `skyloc embed` descriptors
    /// (a ranked-list file for `skyloc eval retrieval`).
    Retrieve(retrieve::RetrieveArgs),
    /// Poses of drone frames against a map: enhance, retrieve, regress,
    /// refine with ICP (pose file + JSON report; evaluated on flights).
    Localize(localize::LocalizeArgs),
    /// One camera frame against a georeferenced map picture and its
    /// elevation (keypoints, matching, PnP): no depth, no GNSS; writes
    /// POSE.json.
    Locate(locate::LocateArgs),
    /// One HTML / Markdown / JSON report with pictures: retrieval,
    /// localisation runs, ICP, enhancement.
    Report(report::ReportArgs),
    /// Train the learned stages (CPU).
    #[command(subcommand)]
    Train(train::TrainCommand),
    /// Time reading a point cloud (used by `cargo xtask bench io`); prints
    /// one JSON line. Threads follow RAYON_NUM_THREADS.
    #[command(hide = true)]
    BenchRead {
        /// The point cloud.
        file: PathBuf,
        /// Timed repetitions (after one warm-up read).
        #[arg(long, default_value_t = 3)]
        repeat: usize,
    },
}

/// An input problem found by the CLI itself (reported with exit code 2).
#[derive(Debug)]
pub struct BadInput(pub String);

impl std::fmt::Display for BadInput {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BadInput {}

/// A [`BadInput`] found by the CLI itself, as an [`anyhow::Error`].
pub(crate) fn bad(msg: impl Into<String>) -> anyhow::Error {
    anyhow::Error::new(BadInput(msg.into()))
}

/// PLY encodings on the command line.
#[derive(Debug, Clone, Copy, ValueEnum)]
enum PlyArg {
    Ascii,
    BinaryLe,
    BinaryBe,
}

/// PCD encodings on the command line.
#[derive(Debug, Clone, Copy, ValueEnum)]
enum PcdArg {
    Ascii,
    Binary,
}

/// One line: the context chain joined, innermost cause last, each cause
/// once (an error that already prints its source, such as "file: No such
/// file or directory", is not followed by that source again).
fn error_line(err: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in err.chain() {
        let text = cause.to_string();
        if text.is_empty() || line.ends_with(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line
}

/// The kind of a failure: that of the outermost cause in the chain that says
/// what it is (a library error delegates to the error it wraps), or
/// [`ErrorKind::Internal`] when none does.
///
/// anyhow erases the library error types, so [`classify`] looks each cause
/// up once among the workspace's error types; what a type counts as bad
/// input is decided by that type's own [`Classify`] implementation, not
/// here.
fn error_kind(err: &anyhow::Error) -> ErrorKind {
    err.chain()
        .find_map(classify)
        .unwrap_or(ErrorKind::Internal)
}

/// The kind of one cause, when its type is one of skyloc's (or an OS error).
fn classify(cause: &(dyn std::error::Error + 'static)) -> Option<ErrorKind> {
    fn kind_of<E: Classify + std::error::Error + 'static>(
        cause: &(dyn std::error::Error + 'static),
    ) -> Option<ErrorKind> {
        cause.downcast_ref::<E>().map(Classify::kind)
    }
    if cause.is::<BadInput>() {
        return Some(ErrorKind::BadInput);
    }
    if let Some(e) = cause.downcast_ref::<std::io::Error>() {
        return Some(skyloc_core::io_kind(e));
    }
    kind_of::<skyloc_core::Error>(cause)
        .or_else(|| kind_of::<skyloc_nn::Error>(cause))
        .or_else(|| kind_of::<skyloc_icp::Error>(cause))
        .or_else(|| kind_of::<skyloc_metrics::Error>(cause))
        .or_else(|| kind_of::<skyloc_sim::Error>(cause))
        .or_else(|| kind_of::<skyloc_dataset::Error>(cause))
        .or_else(|| kind_of::<skyloc_match::Error>(cause))
        .or_else(|| kind_of::<skyloc_enhance::Error>(cause))
        .or_else(|| kind_of::<skyloc_features::Error>(cause))
        .or_else(|| kind_of::<skyloc_pose::Error>(cause))
        .or_else(|| kind_of::<skyloc_report::Error>(cause))
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            let bad_input = error_kind(&err) == ErrorKind::BadInput;
            let line = error_line(&err);
            eprintln!("skyloc: error: {}", line.replace('\n', " "));
            ExitCode::from(if bad_input {
                EXIT_BAD_INPUT
            } else {
                EXIT_FAILURE
            })
        }
    }
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Info { file, json } => {
            let info = skyloc_io::info::inspect(&file)?;
            if json {
                println!("{}", serde_json::to_string(&info)?);
            } else {
                print!("{}:\n{}", file.display(), info.to_text());
            }
        }
        Command::Convert {
            input,
            output,
            ply,
            pcd,
            f32,
        } => {
            let options = WriteOptions {
                ply: match ply {
                    PlyArg::Ascii => PlyEncoding::Ascii,
                    PlyArg::BinaryLe => PlyEncoding::BinaryLittleEndian,
                    PlyArg::BinaryBe => PlyEncoding::BinaryBigEndian,
                },
                pcd: match pcd {
                    PcdArg::Ascii => PcdEncoding::Ascii,
                    PcdArg::Binary => PcdEncoding::Binary,
                },
                position_precision: if f32 { Precision::F32 } else { Precision::F64 },
            };
            let cloud = pointcloud::read(&input)?;
            pointcloud::write(&output, &cloud, &options)?;
            eprintln!("wrote {} points to {}", cloud.len(), output.display());
        }
        Command::Generate(cmd) => generate::run(cmd)?,
        Command::Sim(cmd) => sim::run(cmd)?,
        Command::Dataset(cmd) => dataset::run(cmd)?,
        Command::Register(args) => register::register_cmd(args)?,
        Command::Merge(args) => register::merge_cmd(args)?,
        Command::Eval(cmd) => eval::run(cmd)?,
        Command::Enhance(args) => enhance::run(args)?,
        Command::Embed(args) => embed::run(args)?,
        Command::Retrieve(args) => retrieve::run(args)?,
        Command::Localize(args) => localize::run(args)?,
        Command::Locate(args) => locate::run(args)?,
        Command::Report(args) => report::run(args)?,
        Command::Train(cmd) => train::run(cmd)?,
        Command::BenchRead { file, repeat } => bench_read(&file, repeat)?,
    }
    Ok(())
}

/// Read `file` once to warm the page cache, then `repeat` timed reads.
fn bench_read(file: &std::path::Path, repeat: usize) -> anyhow::Result<()> {
    let mut points = pointcloud::read(file)?.len();
    let mut times = Vec::with_capacity(repeat.max(1));
    for _ in 0..repeat.max(1) {
        let start = std::time::Instant::now();
        let cloud = pointcloud::read(file)?;
        times.push(start.elapsed().as_secs_f64());
        points = cloud.len();
        drop(cloud);
    }
    times.sort_by(f64::total_cmp);
    let best = times.first().copied().unwrap_or(f64::NAN);
    let median = times.get(times.len() / 2).copied().unwrap_or(f64::NAN);
    println!(
        "{}",
        serde_json::json!({
            "file": file.display().to_string(),
            "points": points,
            "best_s": best,
            "median_s": median,
        })
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;

    fn io(kind: std::io::ErrorKind) -> skyloc_core::Error {
        skyloc_core::Error::io("out/cloud.ply", std::io::Error::from(kind))
    }

    #[test]
    fn exit_code_follows_each_error_types_own_kind() {
        // A full disk is not bad input, though it is a skyloc-core error.
        let full = anyhow::Error::new(io(std::io::ErrorKind::StorageFull)).context("convert");
        assert_eq!(error_kind(&full), ErrorKind::Environment);
        let missing = anyhow::Error::new(io(std::io::ErrorKind::NotFound)).context("convert");
        assert_eq!(error_kind(&missing), ErrorKind::BadInput);
        // A wrapper delegates to what it wraps, through any context.
        let parse = skyloc_core::Error::parse("a.pcd", skyloc_core::Location::Line(2), "no FIELDS");
        let pose = skyloc_pose::Error::from(parse);
        let err = anyhow::Error::new(pose).context("localize");
        assert_eq!(error_kind(&err), ErrorKind::BadInput);
        assert_eq!(error_line(&err), "localize: a.pcd: line 2: no FIELDS");
        let train = anyhow::Error::new(skyloc_nn::Error::Train("loss is NaN".into()));
        assert_eq!(error_kind(&train), ErrorKind::Internal);
        // The CLI's own findings, and OS errors met by the CLI directly.
        assert_eq!(error_kind(&bad("give -o OUT")), ErrorKind::BadInput);
        let os = Err::<(), _>(std::io::Error::from(std::io::ErrorKind::ReadOnlyFilesystem))
            .context("writing report.json")
            .unwrap_err();
        assert_eq!(error_kind(&os), ErrorKind::Environment);
        assert_eq!(error_kind(&anyhow::anyhow!("untyped")), ErrorKind::Internal);
    }
}

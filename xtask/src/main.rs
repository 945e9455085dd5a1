//! `cargo xtask`: project automation. It stays thin: it builds the `skyloc`
//! binary and drives it; the work lives in the crates.
//!
//! * `cargo xtask demo` — the README's first command: generates built-in
//!   synthetic data and runs `skyloc` on it.
//! * `cargo xtask build-dataset` — a GTA-UAV-compatible dataset from a
//!   simulated flight, a flight folder or an OpenDroneMap survey.
//! * `cargo xtask eval` — evaluation reports (synthetic inputs by default).
//! * `cargo xtask train` — reproduces the shipped models.
//! * `cargo xtask bench io` — point-cloud reader throughput, side by side
//!   with the Python/C++ references when available.
//! * `cargo xtask tidy` — the workspace's structural rules, checked.

mod bench;
mod dataset;
mod eval;
mod tidy;
mod train;

use anyhow::{Context as _, bail};
use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};
use std::process::Command;

#[derive(Debug, Parser)]
#[command(name = "cargo xtask")]
struct Cli {
    #[command(subcommand)]
    command: Task,
}

#[derive(Debug, Subcommand)]
enum Task {
    /// Generate synthetic data and run skyloc on it (no downloads, no data).
    Demo {
        /// Output folder.
        #[arg(long, default_value = "target/skyloc/demo")]
        out: PathBuf,
        /// Also write a Rerun recording (out/demo.rrd); builds skyloc with
        /// the `rerun` feature.
        #[arg(long)]
        rerun: bool,
        /// Frames of the simulated flight (CI runs the default; 100 or more
        /// give rates that move by at most a point per frame).
        #[arg(long, default_value_t = DEMO_FRAMES)]
        frames: usize,
    },
    /// Build a dataset: from a simulated procedural flight (default), a
    /// flight folder (`--flight`) or an OpenDroneMap survey (`--odm`).
    BuildDataset(dataset::BuildDatasetArgs),
    /// Evaluation: synthetic self-check (no arguments) or a retrieval run
    /// (--json test.json --query .. --gallery ..); writes target/skyloc/eval/report.md.
    Eval(eval::EvalArgs),
    /// Reproduce the shipped models (enhance, features, pose) with the
    /// commands their docs record; says whether the bytes match.
    Train(train::TrainArgs),
    /// Run benchmarks and print comparison tables.
    #[command(subcommand)]
    Bench(bench::BenchTask),
    /// Check the workspace's structural rules (dependency rule of
    /// docs/ARCHITECTURE.md, light crates, unused dependencies, import
    /// loops, each library crate building alone, the rerun feature).
    Tidy(tidy::TidyArgs),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Task::Demo { out, rerun, frames } => demo(&out, rerun, frames),
        Task::Bench(task) => bench::run(task),
        Task::BuildDataset(args) => dataset::run(&args).map(|_| ()),
        Task::Eval(args) => eval::run(args),
        Task::Train(args) => train::run(&args),
        Task::Tidy(args) => tidy::run(&args),
    }
}

/// The workspace root (the parent of this crate's manifest directory).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// How to build the `skyloc` binary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Profile {
    /// The dev profile over the whole workspace: dependencies at opt-level
    /// 3 (root Cargo.toml), our crates at 1, and the same feature
    /// unification as `cargo test --workspace`, so after the tests (or
    /// before them) nothing is compiled twice. Used by `demo`, which mostly
    /// checks that the pipeline runs.
    Dev,
    /// `--release`: for benchmarks and long dataset builds.
    Release,
}

/// Build the `skyloc` binary and return its path.
pub fn build_skyloc(profile: Profile) -> anyhow::Result<PathBuf> {
    build_skyloc_with(profile, &[])
}

/// [`build_skyloc`] with extra cargo arguments (e.g. `--features`).
pub fn build_skyloc_with(profile: Profile, extra: &[&str]) -> anyhow::Result<PathBuf> {
    let root = workspace_root();
    let args: &[&str] = match profile {
        // `--tests` turns on the dev-dependencies, whose features take part
        // in unification: without it, cargo would rebuild tract and candle.
        Profile::Dev => &["build", "--quiet", "--workspace", "--bins", "--tests"],
        Profile::Release => &[
            "build",
            "--release",
            "--quiet",
            "--package",
            "skyloc-cli",
            "--bin",
            "skyloc",
        ],
    };
    let status = Command::new(env!("CARGO"))
        .current_dir(&root)
        .args(args)
        .args(extra)
        .status()
        .context("running cargo build")?;
    if !status.success() {
        bail!("cargo build of skyloc failed");
    }
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target"));
    let dir = match profile {
        Profile::Dev => "debug",
        Profile::Release => "release",
    };
    Ok(target.join(dir).join("skyloc"))
}

/// Run `skyloc` with `args`, failing when it fails.
pub fn skyloc(bin: &Path, args: &[&str]) -> anyhow::Result<()> {
    eprintln!("$ skyloc {}", args.join(" "));
    let status = Command::new(bin)
        .args(args)
        .status()
        .with_context(|| format!("running {}", bin.display()))?;
    if !status.success() {
        bail!("skyloc {} failed ({status})", args.join(" "));
    }
    Ok(())
}

/// Frames of the demo's simulated flight by default (what CI runs: the
/// night runs cost 0.5-2.5 s per frame).
const DEMO_FRAMES: usize = 40;

fn demo(out: &Path, rerun: bool, frames: usize) -> anyhow::Result<()> {
    if frames == 0 {
        bail!("--frames must be at least 1");
    }
    let frames_s = frames.to_string();
    let bin = if rerun {
        build_skyloc_with(Profile::Dev, &["--features", "skyloc-cli/rerun"])?
    } else {
        build_skyloc(Profile::Dev)?
    };
    let out = if out.is_absolute() {
        out.to_path_buf()
    } else {
        workspace_root().join(out)
    };
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    let cloud = out.join("terrain.ply");
    let cloud_s = cloud.to_string_lossy();
    skyloc(
        &bin,
        &["generate", "cloud", "-o", &cloud_s, "--points", "200000"],
    )?;
    skyloc(&bin, &["info", &cloud_s])?;
    let pcd = out.join("terrain.pcd");
    let pcd_s = pcd.to_string_lossy();
    skyloc(&bin, &["convert", &cloud_s, &pcd_s])?;
    skyloc(&bin, &["info", "--json", &pcd_s])?;
    let dsm = out.join("dsm.tif");
    let dsm_s = dsm.to_string_lossy();
    skyloc(&bin, &["generate", "dsm", "-o", &dsm_s])?;
    skyloc(&bin, &["info", &dsm_s])?;
    // A procedural scene, a simulated day/night flight over it, and a
    // GTA-UAV-compatible dataset built from that flight.
    let flight = out.join("flight");
    let flight_s = flight.to_string_lossy();
    skyloc(
        &bin,
        &["sim", "flight", "-o", &flight_s, "--frames", &frames_s],
    )?;
    let dataset = out.join("dataset");
    let dataset_s = dataset.to_string_lossy();
    skyloc(
        &bin,
        &["dataset", "build", &flight_s, "-o", &dataset_s, "--quiet"],
    )?;
    // The shipped low-light enhancer on the flight's night variants.
    let night = flight.join("variants").join("night");
    let enhanced = out.join("night-enhanced");
    skyloc(
        &bin,
        &[
            "enhance",
            &night.to_string_lossy(),
            "-o",
            &enhanced.to_string_lossy(),
        ],
    )?;
    // The whole localisation pipeline with the shipped models (enhance,
    // retrieve, regress, match the frame to the ortho + PnP, ICP against
    // the DSM), day and night, without GNSS, evaluated against the
    // flight's ground truth; the same without the matching stage;
    // retrieval alone as the baseline row; the flight's noisy GNSS/IMU
    // priors refined by ICP alone, and searched by matching within a
    // 300 m radius; the drifted priors searched the same way, day and
    // night.
    // The map photo from another day: the frames in autumn light with
    // cloud shadows and a light blur (after the dataset, which keeps the
    // flight's own variants only).
    skyloc(
        &bin,
        &[
            "sim",
            "degrade",
            &flight_s,
            "--variant",
            "appearance",
            "--preset",
            "appearance",
        ],
    )?;
    // Dead-reckoning priors after GNSS loss: the flight's GNSS/IMU noise
    // plus a drift that grows to 300 m at the last frame.
    let drifted = out.join("priors-drift-300m.txt");
    let drifted_s = drifted.to_string_lossy();
    skyloc(
        &bin,
        &[
            "sim", "priors", &flight_s, "-o", &drifted_s, "--drift", "300",
        ],
    )?;
    let drift_run = [
        "--from-prior",
        "--priors",
        &drifted_s,
        "--prior-radius",
        "300",
    ];
    let drift_night = [
        "--variant",
        "night",
        "--from-prior",
        "--priors",
        &drifted_s,
        "--prior-radius",
        "300",
    ];
    let reports = localize_runs(
        &bin,
        &out,
        &flight_s,
        &dataset_s,
        &["--dsm-from", &flight_s],
        &[
            ("poses-day.txt", &[]),
            ("poses-night.txt", &["--variant", "night"]),
            ("poses-day-no-match.txt", &["--no-match"]),
            (
                "poses-night-no-match.txt",
                &["--variant", "night", "--no-match"],
            ),
            (
                "poses-day-retrieval.txt",
                &["--no-views", "--no-regression", "--no-icp", "--no-match"],
            ),
            (
                "poses-night-retrieval.txt",
                &[
                    "--variant",
                    "night",
                    "--no-views",
                    "--no-regression",
                    "--no-icp",
                    "--no-match",
                ],
            ),
            ("poses-prior-icp.txt", &["--from-prior", "--no-match"]),
            (
                "poses-prior-match.txt",
                &["--from-prior", "--prior-radius", "300"],
            ),
            ("poses-appearance.txt", &["--variant", "appearance"]),
            ("poses-drift-day.txt", &drift_run),
            ("poses-drift-night.txt", &drift_night),
        ],
    )?;
    // One report with pictures over all of it.
    let enhanced_s = enhanced.to_string_lossy();
    report(
        &bin,
        &out,
        &flight_s,
        &dataset_s,
        &[
            "--enhanced",
            &enhanced_s,
            "--title",
            "skyloc demo: procedural scene, day and night",
        ],
        &reports,
        rerun,
    )?;
    let real = match shared_data().map(|d| d.join("brighton")) {
        Some(b) if b.is_dir() => Some(brighton(&bin, &b, &out.join("brighton"), rerun)?),
        _ => {
            eprintln!(
                "skipping the real-data run: ../shared/data/brighton not found (set SKYLOC_SHARED_DATA to the folder holding brighton/)"
            );
            None
        }
    };
    eprintln!("demo outputs are in {}", out.display());
    eprintln!("report: {}", out.join("report.html").display());
    if let Some(r) = real {
        eprintln!("real-data report (Brighton): {}", r.display());
    }
    Ok(())
}

/// The shared real-data folder: `$SKYLOC_SHARED_DATA`, else
/// `../shared/data` beside the workspace.
fn shared_data() -> Option<PathBuf> {
    if let Some(d) = std::env::var_os("SKYLOC_SHARED_DATA") {
        return Some(PathBuf::from(d));
    }
    let d = workspace_root().parent()?.join("shared").join("data");
    d.is_dir().then_some(d)
}

/// The pipeline on a real survey (18 DJI photos over Brighton Beach with
/// their OpenDroneMap ortho, DSM and poses): import, dataset, retrieval,
/// localisation from the images and from the EXIF prior, report. The
/// photos have no depth, so ICP does not run. Returns the report path.
fn brighton(bin: &Path, survey: &Path, out: &Path, rerun: bool) -> anyhow::Result<PathBuf> {
    let flight = out.join("flight");
    let dataset = out.join("dataset");
    let (flight_s, dataset_s) = (flight.to_string_lossy(), dataset.to_string_lossy());
    skyloc(
        bin,
        &[
            "dataset",
            "import-odm",
            &survey.to_string_lossy(),
            "-o",
            &flight_s,
        ],
    )?;
    skyloc(
        bin,
        &["dataset", "build", &flight_s, "-o", &dataset_s, "--quiet"],
    )?;
    let reports = localize_runs(
        bin,
        out,
        &flight_s,
        &dataset_s,
        &[],
        &[
            ("poses-images.txt", &["--no-icp"]),
            ("poses-images-no-match.txt", &["--no-icp", "--no-match"]),
            (
                "poses-retrieval.txt",
                &["--no-icp", "--no-views", "--no-regression", "--no-match"],
            ),
            (
                "poses-prior.txt",
                &["--no-icp", "--from-prior", "--no-match"],
            ),
        ],
    )?;
    report(
        bin,
        out,
        &flight_s,
        &dataset_s,
        &[
            "--title",
            "skyloc on real data: Brighton Beach survey (18 DJI photos, ODM ortho and poses)",
            // The shipped models never saw Brighton: every photo is held out.
            "--all-queries",
        ],
        &reports,
        rerun,
    )?;
    Ok(out.join("report.html"))
}

/// `skyloc localize` of the flight against the dataset once per
/// `(pose file, extra arguments)`, with `common` arguments for all;
/// returns the JSON reports written beside the pose files.
fn localize_runs(
    bin: &Path,
    out: &Path,
    flight: &str,
    dataset: &str,
    common: &[&str],
    runs: &[(&str, &[&str])],
) -> anyhow::Result<Vec<String>> {
    let mut reports = Vec::new();
    for (name, extra) in runs {
        let poses = out.join(name);
        let poses_s = poses.to_string_lossy();
        let mut args = vec!["localize", flight, "--map", dataset, "-o", &poses_s];
        args.extend(common);
        args.extend(*extra);
        skyloc(bin, &args)?;
        reports.push(poses.with_extension("json").to_string_lossy().into_owned());
    }
    Ok(reports)
}

/// `skyloc report` into `out` over the localisation `reports`.
fn report(
    bin: &Path,
    out: &Path,
    flight: &str,
    dataset: &str,
    extra: &[&str],
    reports: &[String],
    rerun: bool,
) -> anyhow::Result<()> {
    let out_s = out.to_string_lossy();
    let rrd = out.join("report.rrd");
    let rrd_s = rrd.to_string_lossy();
    let mut args = vec!["report", "-o", &out_s, "--flight", flight, "--map", dataset];
    args.extend(extra);
    if rerun {
        args.extend(["--rerun", &rrd_s]);
    }
    for r in reports {
        args.extend(["--localize", r.as_str()]);
    }
    skyloc(bin, &args)
}

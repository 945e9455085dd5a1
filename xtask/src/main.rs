//! `cargo xtask`: project automation. It stays thin: it builds the `skyloc`
//! binary and drives it; the work lives in the crates.
//!
//! * `cargo xtask demo` — the README's first command: generates built-in
//!   synthetic data and runs `skyloc` on it.
//! * `cargo xtask build-dataset` — a GTA-UAV-compatible dataset from a
//!   simulated flight, a flight folder or an OpenDroneMap survey.
//! * `cargo xtask eval` — evaluation reports (synthetic inputs by default).
//! * `cargo xtask bench io` — point-cloud reader throughput, side by side
//!   with the Python/C++ references when available.

mod bench;
mod dataset;
mod eval;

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
    },
    /// Build a dataset: from a simulated procedural flight (default), a
    /// flight folder (`--flight`) or an OpenDroneMap survey (`--odm`).
    BuildDataset(dataset::BuildDatasetArgs),
    /// Evaluation: synthetic self-check (no arguments) or a retrieval run
    /// (--json test.json --query .. --gallery ..); writes target/skyloc/eval/report.md.
    Eval(eval::EvalArgs),
    /// Run benchmarks and print comparison tables.
    #[command(subcommand)]
    Bench(bench::BenchTask),
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Task::Demo { out } => demo(&out),
        Task::Bench(task) => bench::run(task),
        Task::BuildDataset(args) => dataset::run(&args).map(|_| ()),
        Task::Eval(args) => eval::run(args),
    }
}

/// The workspace root (the parent of this crate's manifest directory).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// Build the `skyloc` binary in release mode and return its path.
pub fn build_skyloc() -> anyhow::Result<PathBuf> {
    let root = workspace_root();
    let status = Command::new(env!("CARGO"))
        .current_dir(&root)
        .args([
            "build",
            "--release",
            "--quiet",
            "--package",
            "skyloc-cli",
            "--bin",
            "skyloc",
        ])
        .status()
        .context("running cargo build")?;
    if !status.success() {
        bail!("cargo build of skyloc failed");
    }
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target"));
    Ok(target.join("release").join("skyloc"))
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

/// Frames of the demo's simulated flight.
const DEMO_FRAMES: &str = "40";

fn demo(out: &Path) -> anyhow::Result<()> {
    let bin = build_skyloc()?;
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
        &["sim", "flight", "-o", &flight_s, "--frames", DEMO_FRAMES],
    )?;
    let dataset = out.join("dataset");
    let dataset_s = dataset.to_string_lossy();
    skyloc(
        &bin,
        &["dataset", "build", &flight_s, "-o", &dataset_s, "--quiet"],
    )?;
    eprintln!("demo outputs are in {}", out.display());
    Ok(())
}

//! `skyloc eval`: evaluation reports on top of `skyloc-metrics`.
//!
//! Every subcommand prints Markdown (the published table layouts, with a
//! header stating the conventions) or, with `--json`, one JSON object on one
//! line; `--out DIR` also writes `report.md`, `report.json` (pretty) and the
//! plots of the report (each as SVG and PNG) into `DIR`. Bad input (sizes, NaN, unknown or
//! duplicate names, empty query sets, malformed lines) is an error naming
//! the file and line, reported by `main` with exit code 2.

mod commands;

pub use commands::{
    ImageArgs, PoseArgs, RankArgs, RetrievalArgs, RigSimArgs, SCHEMA_COMMANDS, StatsArgs,
    report_schema,
};

use anyhow::Context as _;
use clap::{Args, Subcommand};
use serde::Serialize;
use skyloc_metrics::plot::LinePlot;
use std::path::{Path, PathBuf};

/// PNG plots are drawn at this multiple of the SVG size (1280 x 840).
const PNG_SCALE: u32 = 2;

/// `skyloc eval` subcommands.
#[derive(Debug, Subcommand)]
pub enum EvalCommand {
    /// Drone-to-satellite retrieval (GTA-UAV-style test JSON plus
    /// descriptors, a score matrix or ranked lists): R@K, R@top1%, AP, SDM,
    /// Dis, accuracy vs distance, altitude bands.
    Retrieval(RetrievalArgs),
    /// 6-DoF localisation recall per threshold and condition, medians.
    Pose(PoseArgs),
    /// The seed's two-camera rig simulation: current vs modified method.
    RigSim(RigSimArgs),
    /// Rank methods on a leaderboard (CSV or JSON): Copeland and Borda, with
    /// the balance tie-break.
    Rank(RankArgs),
    /// Error statistics (RMSE, mean, median, std, max), ATE after SE(3) and
    /// Sim(3) Umeyama alignment, RPE.
    Stats(StatsArgs),
    /// Image quality: PSNR, SSIM, no-reference SNR.
    Image(ImageArgs),
    /// Print the JSON Schema of a subcommand's `--json` / report.json output
    /// (the published copies are docs/schemas/eval-*.schema.json).
    Schema(SchemaArgs),
}

/// `skyloc eval schema`.
#[derive(Debug, Clone, Args)]
pub struct SchemaArgs {
    /// The subcommand: retrieval, pose, rig-sim, rank, stats or image.
    pub command: String,
}

/// Output options shared by every subcommand.
#[derive(Debug, Clone, Args)]
pub struct OutputArgs {
    /// Print one JSON object (one line) instead of Markdown.
    #[arg(long)]
    pub json: bool,
    /// Also write report.md, report.json and the plots (SVG and PNG) into this folder.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

/// A finished report: Markdown, JSON and named plots.
#[derive(Debug, Clone)]
pub struct Report {
    /// The Markdown document.
    pub markdown: String,
    /// The JSON document.
    pub json: serde_json::Value,
    /// `(file stem, plot)` pairs: written as `{stem}.svg` and `{stem}.png`.
    pub plots: Vec<(String, LinePlot)>,
}

impl Report {
    /// A report from Markdown and a serialisable value.
    pub fn new(command: &str, markdown: String, value: &impl Serialize) -> anyhow::Result<Self> {
        let mut json = serde_json::to_value(value)?;
        if let Some(obj) = json.as_object_mut() {
            obj.insert("command".into(), serde_json::Value::from(command));
        }
        Ok(Self {
            markdown,
            json,
            plots: Vec::new(),
        })
    }
}

/// The output options of a command (`None` for `schema`).
fn output_of(cmd: &EvalCommand) -> Option<&OutputArgs> {
    Some(match cmd {
        EvalCommand::Retrieval(a) => &a.output,
        EvalCommand::Pose(a) => &a.output,
        EvalCommand::RigSim(a) => &a.output,
        EvalCommand::Rank(a) => &a.output,
        EvalCommand::Stats(a) => &a.output,
        EvalCommand::Image(a) => &a.output,
        EvalCommand::Schema(_) => return None,
    })
}

/// Builds the report of a command (no output written).
pub fn build(cmd: &EvalCommand) -> anyhow::Result<Report> {
    match cmd {
        EvalCommand::Retrieval(a) => commands::retrieval(a),
        EvalCommand::Pose(a) => commands::pose(a),
        EvalCommand::RigSim(a) => commands::rig_sim(a),
        EvalCommand::Rank(a) => commands::rank(a),
        EvalCommand::Stats(a) => commands::stats(a),
        EvalCommand::Image(a) => commands::image(a),
        EvalCommand::Schema(a) => Err(crate::BadInput(format!(
            "'schema {}' prints a schema, not a report",
            a.command
        ))
        .into()),
    }
}

/// Writes `report.md`, `report.json` and the plots (SVG, and PNG at twice
/// the SVG size) into `dir` (atomically, file by file).
pub fn write_report(dir: &Path, report: &Report) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    skyloc_core::fsutil::write_bytes_atomic(&dir.join("report.md"), report.markdown.as_bytes())?;
    let mut json = serde_json::to_string_pretty(&report.json)?;
    json.push('\n');
    skyloc_core::fsutil::write_bytes_atomic(&dir.join("report.json"), json.as_bytes())?;
    for (stem, plot) in &report.plots {
        write_line_plot(dir, stem, plot)?;
    }
    Ok(())
}

/// Writes a line plot as `{stem}.svg` and `{stem}.png` (at [`PNG_SCALE`]
/// times the SVG size) into `dir`, atomically file by file.
pub(crate) fn write_line_plot(dir: &Path, stem: &str, plot: &LinePlot) -> anyhow::Result<()> {
    let svg = dir.join(format!("{stem}.svg"));
    skyloc_core::fsutil::write_bytes_atomic(&svg, plot.to_svg().as_bytes())?;
    let raster = plot.to_rgb(PNG_SCALE);
    let img = image::RgbImage::from_raw(raster.width, raster.height, raster.pixels)
        .context("plot raster size")?;
    skyloc_report::figures::write_png(&img, &dir.join(format!("{stem}.png")))?;
    Ok(())
}

/// Runs `skyloc eval <cmd>`.
pub fn run(cmd: EvalCommand) -> anyhow::Result<()> {
    if let EvalCommand::Schema(a) = &cmd {
        let schema = report_schema(&a.command).ok_or_else(|| {
            crate::BadInput(format!(
                "no report schema for '{}' (one of: {})",
                a.command,
                SCHEMA_COMMANDS.join(", ")
            ))
        })?;
        println!("{}", serde_json::to_string_pretty(&schema)?);
        return Ok(());
    }
    let report = build(&cmd)?;
    let Some(out) = output_of(&cmd) else {
        return Ok(());
    };
    if let Some(dir) = &out.out {
        write_report(dir, &report)?;
        eprintln!(
            "wrote report.md, report.json and {} plot(s) (SVG + PNG) to {}",
            report.plots.len(),
            dir.display()
        );
    }
    if out.json {
        println!("{}", serde_json::to_string(&report.json)?);
    } else {
        print!("{}", report.markdown);
    }
    Ok(())
}

#[cfg(test)]
mod tests;

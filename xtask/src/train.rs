//! `cargo xtask train`: reproduces the shipped models with the commands
//! their docs record (docs/ENHANCE.md, docs/FEATURES.md, docs/POSE.md),
//! then says, per model, whether the new ONNX is byte-identical to the
//! shipped one and where the new metrics are. Training is seeded and its
//! parallel reductions have a fixed order, so on the same thread count the
//! bytes should match.
//!
//! Measured on the 2-core VM: `cargo xtask train enhance` rebuilt the
//! shipped `enhance.onnx` byte for byte (release build 15 min, training
//! 201 s); `cargo xtask train features` rebuilt the shipped `effivgg.onnx`
//! byte for byte (about 16 min: simulation, dataset build, 588 s of
//! training). `cargo xtask train pose` (2026-12-21, about 40 min on the
//! shared VM: 1,276 s of training, then 12,800 views rendered and
//! embedded) rebuilt the shipped `views.npy` and `views.json` byte for
//! byte; the `pose.onnx` it wrote is the one shipped since, and a second
//! `skyloc train pose` from the same rendered flights (321 s of training
//! on a quiet VM) wrote the same bytes and the same loss at every logged
//! step. (The regressor shipped before, trained on 2026-12-15 by commit
//! 1b252cf, was not reproducible by the current code: the losses parted
//! from step 25 on, 4.7578 against 4.7645.)

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use clap::{Args, ValueEnum};

use crate::{Profile, build_skyloc, skyloc, workspace_root};

/// Which model to train.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Which {
    /// The low-light enhancer (crates/skyloc-enhance/model).
    Enhance,
    /// EffiVGG (crates/skyloc-features/model).
    Features,
    /// The pose regressor (crates/skyloc-pose/model).
    Pose,
    /// All three, in that order.
    All,
}

/// Arguments of `cargo xtask train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Which model.
    #[arg(value_enum, default_value_t = Which::All)]
    which: Which,
    /// Output folder (one subfolder per model; runs resume).
    #[arg(long, default_value = "target/skyloc/train")]
    out: PathBuf,
    /// Training threads (the shipped models used 2).
    #[arg(long, default_value_t = 2)]
    threads: usize,
}

/// Runs `cargo xtask train`.
pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    let bin = build_skyloc(Profile::Release)?;
    let out = if args.out.is_absolute() {
        args.out.clone()
    } else {
        workspace_root().join(&args.out)
    };
    let threads = args.threads.to_string();
    let mut results = Vec::new();
    let all = args.which == Which::All;
    if all || args.which == Which::Enhance {
        let run = out.join("enhance");
        skyloc(
            &bin,
            &[
                "train",
                "enhance",
                "--out",
                &run.to_string_lossy(),
                "--threads",
                &threads,
            ],
        )?;
        results.push((
            "enhance",
            run.join("enhance.onnx"),
            "skyloc-enhance/model/enhance.onnx".to_owned(),
        ));
    }
    if all || args.which == Which::Features {
        let dir = out.join("features");
        let flight = dir.join("flight");
        let ds = dir.join("ds");
        let run = dir.join("run");
        let (flight_s, ds_s) = (flight.to_string_lossy(), ds.to_string_lossy());
        skyloc(
            &bin,
            &[
                "sim",
                "flight",
                "-o",
                &flight_s,
                "--frames",
                "400",
                "--flight-seed",
                "3",
            ],
        )?;
        skyloc(
            &bin,
            &["dataset", "build", &flight_s, "-o", &ds_s, "--quiet"],
        )?;
        skyloc(
            &bin,
            &[
                "train",
                "features",
                "--dataset",
                &ds_s,
                "--out",
                &run.to_string_lossy(),
                "--size",
                "96",
                "--steps",
                "300",
                "--threads",
                &threads,
            ],
        )?;
        results.push((
            "features",
            run.join("effivgg.onnx"),
            "skyloc-features/model/effivgg.onnx".to_owned(),
        ));
    }
    if all || args.which == Which::Pose {
        let dir = out.join("pose");
        let train = dir.join("train-flight");
        let test = dir.join("test-flight");
        let run = dir.join("run");
        let (train_s, test_s) = (train.to_string_lossy(), test.to_string_lossy());
        skyloc(
            &bin,
            &[
                "sim",
                "flight",
                "-o",
                &train_s,
                "--frames",
                "1600",
                "--flight-seed",
                "21",
                "--size-px",
                "256",
                "192",
            ],
        )?;
        skyloc(
            &bin,
            &[
                "sim",
                "flight",
                "-o",
                &test_s,
                "--frames",
                "150",
                "--flight-seed",
                "22",
            ],
        )?;
        skyloc(
            &bin,
            &[
                "train",
                "pose",
                "--flight",
                &train_s,
                "--test",
                &test_s,
                "--out",
                &run.to_string_lossy(),
                "--threads",
                &threads,
            ],
        )?;
        results.push((
            "pose",
            run.join("pose.onnx"),
            "skyloc-pose/model/pose.onnx".to_owned(),
        ));
        // The rendered-view database shipped beside it (docs/POSE.md).
        let views_flight = dir.join("views-flight");
        let views = dir.join("views");
        let vf = views_flight.to_string_lossy();
        skyloc(
            &bin,
            &[
                "sim",
                "flight",
                "-o",
                &vf,
                "--frames",
                "12800",
                "--flight-seed",
                "24",
                "--size-px",
                "128",
                "96",
            ],
        )?;
        skyloc(
            &bin,
            &[
                "train",
                "views",
                "--flight",
                &vf,
                "-o",
                &views.to_string_lossy(),
            ],
        )?;
        for f in ["views.npy", "views.json"] {
            results.push((
                "pose views",
                views.join(f),
                format!("skyloc-pose/model/{f}"),
            ));
        }
    }
    println!("| model | new file | same bytes as the shipped one |");
    println!("|---|---|---|");
    for (name, new, shipped) in results {
        let shipped = workspace_root().join("crates").join(&shipped);
        println!(
            "| {name} | {} | {} |",
            new.display(),
            if same_bytes(&new, &shipped)? {
                "yes"
            } else {
                "no (the run's metrics are in its folder: metrics.json, or report.json for pose)"
            }
        );
    }
    Ok(())
}

fn same_bytes(a: &Path, b: &Path) -> anyhow::Result<bool> {
    let x = std::fs::read(a).with_context(|| format!("reading {}", a.display()))?;
    let y = std::fs::read(b).with_context(|| format!("reading {}", b.display()))?;
    Ok(x == y)
}

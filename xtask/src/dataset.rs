//! `cargo xtask build-dataset`: a dataset from a built-in procedural
//! flight (the default), a flight folder, or an OpenDroneMap survey.

use crate::{build_skyloc, skyloc, workspace_root};
use clap::Args;
use std::path::{Path, PathBuf};

#[derive(Debug, Args)]
pub struct BuildDatasetArgs {
    /// Output folder (the flight goes to `<out>/flight`, the dataset to
    /// `<out>/dataset`).
    #[arg(long, default_value = "target/skyloc/dataset")]
    out: PathBuf,
    /// Use this flight folder instead of simulating one.
    #[arg(long, conflicts_with = "odm")]
    flight: Option<PathBuf>,
    /// Import this OpenDroneMap-style survey instead of simulating a flight.
    #[arg(long)]
    odm: Option<PathBuf>,
    /// Frames of the simulated flight.
    #[arg(long, default_value_t = 60)]
    frames: usize,
    /// Seed of the simulated scene.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Build in this many shards (one after the other here; on a cluster,
    /// one per node) and merge them.
    #[arg(long, default_value_t = 1)]
    shards: usize,
    /// Extra arguments for `skyloc dataset build` (after `--`).
    #[arg(last = true)]
    extra: Vec<String>,
}

fn abs(p: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        workspace_root().join(p)
    }
}

pub fn run(args: &BuildDatasetArgs) -> anyhow::Result<PathBuf> {
    let bin = build_skyloc(crate::Profile::Release)?;
    let out = abs(&args.out);
    let flight = match (&args.flight, &args.odm) {
        (Some(f), _) => abs(f),
        (None, Some(odm)) => {
            let flight = out.join("flight");
            skyloc(
                &bin,
                &[
                    "dataset",
                    "import-odm",
                    &abs(odm).to_string_lossy(),
                    "-o",
                    &flight.to_string_lossy(),
                ],
            )?;
            flight
        }
        (None, None) => {
            let flight = out.join("flight");
            let frames = args.frames.to_string();
            let seed = args.seed.to_string();
            skyloc(
                &bin,
                &[
                    "sim",
                    "flight",
                    "-o",
                    &flight.to_string_lossy(),
                    "--frames",
                    &frames,
                    "--seed",
                    &seed,
                ],
            )?;
            flight
        }
    };
    let dataset = out.join("dataset");
    let flight_s = flight.to_string_lossy().into_owned();
    let dataset_s = dataset.to_string_lossy().into_owned();
    let mut base: Vec<String> = vec![
        "dataset".into(),
        "build".into(),
        flight_s.clone(),
        "-o".into(),
        dataset_s.clone(),
    ];
    base.extend(args.extra.iter().cloned());
    if args.shards <= 1 {
        let argv: Vec<&str> = base.iter().map(String::as_str).collect();
        skyloc(&bin, &argv)?;
    } else {
        for i in 0..args.shards {
            let mut argv: Vec<String> = base.clone();
            argv.push("--shard".into());
            argv.push(format!("{i}/{}", args.shards));
            let argv: Vec<&str> = argv.iter().map(String::as_str).collect();
            skyloc(&bin, &argv)?;
        }
        skyloc(&bin, &["dataset", "merge", &flight_s, "-o", &dataset_s])?;
    }
    eprintln!("dataset in {}", dataset.display());
    Ok(dataset)
}

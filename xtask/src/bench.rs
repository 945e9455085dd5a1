//! `cargo xtask bench ...`: benchmark drivers that print comparison tables.
//!
//! `bench all` runs every benchmark example and collects their tables
//! into one Markdown file (`target/skyloc/bench/BENCH.md`).
//!
//! `bench io` measures point-cloud reading throughput (points/s) of the
//! `skyloc` readers on the real files in `../shared/data` and on generated
//! clouds, at 1 and 2 threads, side by side with Open3D (PLY, PCD) and
//! laspy with lazrs (LAS, LAZ), run in the same session when a Python
//! environment with them exists (`--install-peers` creates it).

use crate::{build_skyloc, workspace_root};
use anyhow::{Context as _, bail};
use clap::Subcommand;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Benchmarks.
#[derive(Debug, Subcommand)]
pub enum BenchTask {
    /// Point-cloud reader throughput vs Open3D and laspy+lazrs.
    Io {
        /// Points in the generated binary clouds.
        #[arg(long, default_value_t = 10_000_000)]
        points: usize,
        /// Points in the generated ASCII clouds.
        #[arg(long, default_value_t = 1_000_000)]
        ascii_points: usize,
        /// Timed repetitions per measurement (the best is reported).
        #[arg(long, default_value_t = 3)]
        repeat: usize,
        /// Python environment with the reference libraries.
        #[arg(long, default_value = "target/bench-venv")]
        venv: PathBuf,
        /// Create the Python environment and install open3d, laspy, lazrs.
        #[arg(long)]
        install_peers: bool,
    },
    /// Every benchmark (retrieval, pairing, depth, rendering, inference,
    /// enhancement, EffiVGG descriptors, localisation, then ICP), with the Python/C++ peers
    /// when installed; the tables go into one Markdown file.
    All {
        /// Python environment with the reference libraries.
        #[arg(long, default_value = "target/bench-venv")]
        venv: PathBuf,
        /// The Markdown file written.
        #[arg(long, default_value = "target/skyloc/bench/BENCH.md")]
        out: PathBuf,
    },
    /// Camera-only localisation (skyloc-match) vs OpenCV (SIFT, ratio 0.8,
    /// solvePnPRansac with SQPnP) on the same files, 1 and 2 threads: a
    /// view rendered from the Autzen ortho and the 18 Brighton photos.
    Match {
        /// Timed repetitions (the median is reported).
        #[arg(long, default_value_t = 3)]
        repeat: usize,
        /// Python environment with opencv-python-headless and numpy
        /// (skyloc only when absent).
        #[arg(long, default_value = "target/bench-venv")]
        venv: PathBuf,
    },
    /// ICP registration time and accuracy vs small_gicp and Open3D on the
    /// same synthetic clouds (see crates/skyloc-icp/benches/RESULTS.md).
    Icp {
        /// Cloud sizes, comma-separated.
        #[arg(long, default_value = "10000,100000")]
        sizes: String,
        /// Python environment with small_gicp and open3d (skipped when
        /// absent).
        #[arg(long, default_value = "target/bench-venv")]
        venv: PathBuf,
    },
}

/// One benchmark of `bench all`: a title and the example it runs.
struct Example {
    title: &'static str,
    package: &'static str,
    example: &'static str,
    /// Extra cargo features.
    features: &'static str,
    /// Arguments; `{python}` is replaced by the peers' interpreter (the
    /// pair is dropped when there is none).
    args: &'static [&'static str],
}

/// Everything `bench all` runs, in order.
const EXAMPLES: [Example; 8] = [
    Example {
        title: "Retrieval evaluation (streaming GEMM engine)",
        package: "skyloc-metrics",
        example: "bench_retrieval",
        features: "",
        args: &[],
    },
    Example {
        title: "Drone-to-tile pairing vs the shapely reference",
        package: "skyloc-dataset",
        example: "bench_pairing",
        features: "",
        args: &["--python", "{python}"],
    },
    Example {
        title: "Top-down depth splats vs the numpy reference",
        package: "skyloc-dataset",
        example: "bench_depth",
        features: "",
        args: &["--python", "{python}"],
    },
    Example {
        title: "Rendering (RGB + depth + labels, 512 x 384)",
        package: "skyloc-sim",
        example: "bench_render",
        features: "",
        args: &[],
    },
    Example {
        title: "Inference engines: one 3x3 conv, tract vs ONNX Runtime",
        package: "skyloc-nn",
        example: "bench_infer",
        features: "onnxruntime",
        args: &[],
    },
    Example {
        title: "Low-light enhancer, frames/s",
        package: "skyloc-enhance",
        example: "bench_enhance",
        features: "onnxruntime",
        args: &[],
    },
    Example {
        title: "EffiVGG descriptors at 384 x 384: fused vs multi-branch",
        package: "skyloc-features",
        example: "bench_features",
        features: "onnxruntime",
        args: &[],
    },
    Example {
        title: "Localisation per frame (enhance + retrieve + views + regress | without views | ICP)",
        package: "skyloc-pose",
        example: "bench_localize",
        features: "onnxruntime",
        args: &[],
    },
];

/// `bench all`: every benchmark example in release mode, their tables
/// collected into one Markdown file, then `bench icp` and `bench io`.
fn bench_all(venv: &Path, out: &Path) -> anyhow::Result<()> {
    let root = workspace_root();
    let venv = if venv.is_absolute() {
        venv.to_path_buf()
    } else {
        root.join(venv)
    };
    let python = venv.join("bin").join("python");
    let python = python
        .exists()
        .then(|| python.to_string_lossy().into_owned());
    if python.is_none() {
        eprintln!(
            "no Python peers at {} (cargo xtask bench io --install-peers creates them): skyloc only",
            venv.display()
        );
    }
    let ort = std::env::var_os("SKYLOC_ORT_LIB").is_some();
    if !ort {
        eprintln!("SKYLOC_ORT_LIB is not set: ONNX Runtime columns are skipped (docs/NN.md)");
    }
    let examples = build_examples(&root, ort)?;
    let mut md = String::from(
        "# skyloc benchmarks\n\nOne run of `cargo xtask bench all` on this machine; compare ratios within a table, not across runs.\n",
    );
    for ex in &EXAMPLES {
        eprintln!("== {}", ex.title);
        let mut args: Vec<String> = Vec::new();
        let mut it = ex.args.iter();
        while let Some(a) = it.next() {
            if *a == "--python" {
                let v = it.next();
                if let (Some(p), Some(_)) = (&python, v) {
                    args.extend(["--python".to_string(), p.clone()]);
                }
            } else {
                args.push((*a).to_string());
            }
        }
        let output = Command::new(examples.join(ex.example))
            .current_dir(&root)
            .args(&args)
            .output()
            .with_context(|| format!("running the {} example", ex.example))?;
        let text = String::from_utf8_lossy(&output.stdout);
        let _ = write!(
            md,
            "\n## {}\n\n`cargo run --release -p {} --example {}",
            ex.title, ex.package, ex.example
        );
        if !args.is_empty() {
            let _ = write!(md, " -- {}", args.join(" "));
        }
        md.push_str("`\n\n");
        if output.status.success() {
            md.push_str(&text);
        } else {
            let _ = writeln!(
                md,
                "failed ({}): {}",
                output.status,
                String::from_utf8_lossy(&output.stderr)
                    .lines()
                    .last()
                    .unwrap_or("")
            );
        }
        print!("{text}");
    }
    let out = if out.is_absolute() {
        out.to_path_buf()
    } else {
        root.join(out)
    };
    std::fs::create_dir_all(out.parent().unwrap_or(&root))
        .with_context(|| format!("creating the folder of {}", out.display()))?;
    std::fs::write(&out, md).with_context(|| format!("writing {}", out.display()))?;
    eprintln!("wrote {}", out.display());
    bench_icp_with("10000,100000", &venv, Some(&examples))?;
    Ok(())
}

/// Builds every example of the workspace once, in release mode (one
/// feature unification for all: building them one `-p` at a time with
/// their own features rebuilds tract and candle several times), with the
/// examples' ONNX Runtime features when `ort`. Returns the examples folder.
fn build_examples(root: &Path, ort: bool) -> anyhow::Result<PathBuf> {
    let mut cmd = Command::new(env!("CARGO"));
    cmd.current_dir(root)
        .args(["build", "--release", "--quiet", "--workspace", "--examples"]);
    let features: Vec<String> = EXAMPLES
        .iter()
        .filter(|e| ort && !e.features.is_empty())
        .map(|e| format!("{}/{}", e.package, e.features))
        .collect();
    if !features.is_empty() {
        cmd.args(["--features", &features.join(",")]);
    }
    eprintln!("building the benchmark examples (release, --workspace)");
    let status = cmd.status().context("running cargo build --examples")?;
    if !status.success() {
        bail!("building the benchmark examples failed");
    }
    Ok(root.join("target").join("release").join("examples"))
}

/// Run a benchmark task.
pub fn run(task: BenchTask) -> anyhow::Result<()> {
    match task {
        BenchTask::All { venv, out } => bench_all(&venv, &out),
        BenchTask::Io {
            points,
            ascii_points,
            repeat,
            venv,
            install_peers,
        } => bench_io(points, ascii_points, repeat, &venv, install_peers),
        BenchTask::Icp { sizes, venv } => bench_icp(&sizes, &venv),
        BenchTask::Match { repeat, venv } => bench_match(repeat, &venv),
    }
}

/// Stopping tolerance (rad and m) shared by both sides of the ICP bench.
const ICP_BENCH_EPS: &str = "1e-5";

fn bench_icp(sizes: &str, venv: &Path) -> anyhow::Result<()> {
    bench_icp_with(sizes, venv, None)
}

/// `bench icp`, with the example binary from `examples` (already built)
/// or else through `cargo run`.
fn bench_icp_with(sizes: &str, venv: &Path, examples: Option<&Path>) -> anyhow::Result<()> {
    let root = workspace_root();
    let dir = root.join("target").join("icp-bench");
    let dir_s = dir.to_string_lossy().into_owned();
    let mut cmd = match examples {
        Some(e) => Command::new(e.join("bench_icp")),
        None => {
            let mut c = Command::new(env!("CARGO"));
            c.args([
                "run",
                "--release",
                "--quiet",
                "-p",
                "skyloc-icp",
                "--example",
                "bench_icp",
                "--",
            ]);
            c
        }
    };
    let status = cmd
        .current_dir(&root)
        .args([sizes, &dir_s])
        .status()
        .context("running the skyloc-icp bench")?;
    if !status.success() {
        bail!("skyloc-icp bench failed");
    }
    let venv = if venv.is_absolute() {
        venv.to_path_buf()
    } else {
        root.join(venv)
    };
    let python = venv.join("bin").join("python");
    if !python_can_import(&python, "small_gicp") {
        eprintln!(
            "small_gicp is not importable from {} (pip install small_gicp open3d there); skyloc only",
            python.display()
        );
        return Ok(());
    }
    if let Some(e) = python_import_error(&python, "open3d") {
        eprintln!(
            "open3d is not importable from {} ({e}): no Open3D rows (on Debian its wheel needs the libusb-1.0-0 package)",
            python.display()
        );
    }
    let status = Command::new(&python)
        .arg(
            root.join("crates")
                .join("skyloc-icp")
                .join("benches")
                .join("peers.py"),
        )
        .args([dir_s.as_str(), sizes, ICP_BENCH_EPS, ICP_BENCH_EPS])
        .status()
        .context("running the reference ICP bench")?;
    if !status.success() {
        bail!("reference ICP bench failed");
    }
    Ok(())
}

const THREADS: [usize; 2] = [1, 2];

struct Measure {
    points: u64,
    best_s: f64,
}

fn parse_measure(stdout: &[u8]) -> anyhow::Result<Measure> {
    let text = String::from_utf8_lossy(stdout);
    let line = text
        .lines()
        .rev()
        .find(|l| l.trim_start().starts_with('{'))
        .context("no JSON result line")?;
    let points = json_number(line, "points").context("no `points`")? as u64;
    let best_s = json_number(line, "best_s").context("no `best_s`")?;
    Ok(Measure { points, best_s })
}

/// Minimal extraction of a numeric field from a flat JSON object (xtask
/// stays dependency-light).
fn json_number(line: &str, key: &str) -> Option<f64> {
    let pat = format!("\"{key}\":");
    let start = line.find(&pat)? + pat.len();
    let rest = line[start..].trim_start();
    let end = rest
        .find(|c: char| !(c.is_ascii_digit() || matches!(c, '.' | '-' | 'e' | 'E' | '+')))
        .unwrap_or(rest.len());
    rest[..end].parse().ok()
}

fn skyloc_read(bin: &Path, file: &Path, repeat: usize, threads: usize) -> anyhow::Result<Measure> {
    let out = Command::new(bin)
        .env("RAYON_NUM_THREADS", threads.to_string())
        .args(["bench-read", "--repeat", &repeat.to_string()])
        .arg(file)
        .output()
        .context("running skyloc bench-read")?;
    if !out.status.success() {
        bail!(
            "skyloc bench-read {} failed: {}",
            file.display(),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    parse_measure(&out.stdout)
}

struct Peers {
    python: PathBuf,
    open3d: bool,
    laspy: bool,
}

fn python_can_import(python: &Path, module: &str) -> bool {
    python_import_error(python, module).is_none()
}

/// Why `import module` fails under `python` (the last line of the
/// traceback), or `None` when it imports.
fn python_import_error(python: &Path, module: &str) -> Option<String> {
    match Command::new(python)
        .args(["-c", &format!("import {module}")])
        .output()
    {
        Ok(o) if o.status.success() => None,
        Ok(o) => Some(
            String::from_utf8_lossy(&o.stderr)
                .lines()
                .last()
                .unwrap_or("import failed")
                .to_string(),
        ),
        Err(e) => Some(e.to_string()),
    }
}

fn find_peers(venv: &Path, install: bool) -> anyhow::Result<Option<Peers>> {
    let venv = if venv.is_absolute() {
        venv.to_path_buf()
    } else {
        workspace_root().join(venv)
    };
    let python = venv.join("bin").join("python");
    if install {
        if !python.exists() {
            eprintln!("creating {}", venv.display());
            let ok = Command::new("python3")
                .args(["-m", "venv"])
                .arg(&venv)
                .status()
                .context("running python3 -m venv")?
                .success();
            if !ok {
                bail!("python3 -m venv {} failed", venv.display());
            }
        }
        let ok = Command::new(&python)
            .args([
                "-m", "pip", "install", "-q", "numpy", "open3d", "laspy", "lazrs",
            ])
            .status()
            .context("running pip")?
            .success();
        if !ok {
            bail!("pip install of the reference libraries failed");
        }
        if !python_can_import(&python, "open3d") {
            // Open3D's wheel links libusb; install it where we can.
            let _ = Command::new("apt-get").args(["update", "-qq"]).status();
            let _ = Command::new("apt-get")
                .args(["install", "-y", "-q", "libusb-1.0-0"])
                .status();
        }
    }
    if !python.exists() {
        eprintln!(
            "no reference environment at {} (run with --install-peers to create it); skyloc only",
            venv.display()
        );
        return Ok(None);
    }
    let peers = Peers {
        open3d: python_can_import(&python, "open3d"),
        laspy: python_can_import(&python, "laspy, lazrs"),
        python,
    };
    if !peers.open3d {
        eprintln!("open3d does not import in the reference environment; skipping it");
    }
    if !peers.laspy {
        eprintln!("laspy/lazrs do not import in the reference environment; skipping them");
    }
    Ok(Some(peers))
}

fn peer_script() -> PathBuf {
    workspace_root()
        .join("xtask")
        .join("scripts")
        .join("bench_io_peers.py")
}

fn peer_read(
    peers: &Peers,
    format: &str,
    file: &Path,
    repeat: usize,
    threads: usize,
) -> anyhow::Result<Option<Measure>> {
    let usable = match format {
        "ply" | "pcd" => peers.open3d,
        "las" | "laz" => peers.laspy,
        _ => false,
    };
    if !usable {
        return Ok(None);
    }
    let out = Command::new(&peers.python)
        .arg(peer_script())
        .args(["read", format])
        .arg(file)
        .args([repeat.to_string(), threads.to_string()])
        .env("OMP_NUM_THREADS", threads.to_string())
        .output()
        .context("running the reference reader")?;
    if !out.status.success() {
        eprintln!(
            "reference reader failed on {}: {}",
            file.display(),
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .last()
                .unwrap_or("")
        );
        return Ok(None);
    }
    parse_measure(&out.stdout).map(Some)
}

fn generate(
    bin: &Path,
    dir: &Path,
    points: usize,
    ascii_points: usize,
) -> anyhow::Result<Vec<PathBuf>> {
    let run = |args: &[&str]| -> anyhow::Result<()> { crate::skyloc(bin, args) };
    let big = dir.join(format!("gen{points}.ply"));
    let small = dir.join(format!("gen{ascii_points}.ply"));
    let mut files = Vec::new();
    for (n, path) in [(points, &big), (ascii_points, &small)] {
        if !path.exists() {
            run(&[
                "generate",
                "cloud",
                "-o",
                &path.to_string_lossy(),
                "--points",
                &n.to_string(),
            ])?;
        }
    }
    let variants = [
        (
            &big,
            format!("gen{points}_f32.ply"),
            vec!["--ply", "binary-le", "--f32"],
        ),
        (
            &big,
            format!("gen{points}_f32.pcd"),
            vec!["--pcd", "binary", "--f32"],
        ),
        (
            &small,
            format!("gen{ascii_points}_ascii.ply"),
            vec!["--ply", "ascii", "--f32"],
        ),
        (
            &small,
            format!("gen{ascii_points}_ascii.pcd"),
            vec!["--pcd", "ascii", "--f32"],
        ),
    ];
    for (src, name, opts) in variants {
        let dst = dir.join(name);
        if !dst.exists() {
            let mut args = vec![
                "convert".to_string(),
                src.to_string_lossy().into_owned(),
                dst.to_string_lossy().into_owned(),
            ];
            args.extend(opts.iter().map(|s| s.to_string()));
            let refs: Vec<&str> = args.iter().map(String::as_str).collect();
            run(&refs)?;
        }
        files.push(dst);
    }
    Ok(files)
}

fn format_of(path: &Path) -> String {
    path.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default()
}

fn bench_io(
    points: usize,
    ascii_points: usize,
    repeat: usize,
    venv: &Path,
    install_peers: bool,
) -> anyhow::Result<()> {
    let bin = build_skyloc(crate::Profile::Release)?;
    let dir = workspace_root()
        .join("target")
        .join("skyloc")
        .join("bench-io");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let peers = find_peers(venv, install_peers)?;

    let mut files = generate(&bin, &dir, points, ascii_points)?;
    if let Some(p) = peers.as_ref().filter(|p| p.laspy && p.open3d) {
        let src = dir.join(format!("gen{points}_f32.ply"));
        for ext in ["las", "laz"] {
            let dst = dir.join(format!("gen{points}.{ext}"));
            if !dst.exists() {
                let ok = Command::new(&p.python)
                    .arg(peer_script())
                    .arg("write-las")
                    .arg(&src)
                    .arg(&dst)
                    .status()
                    .context("writing the generated LAS with laspy")?
                    .success();
                if !ok {
                    eprintln!("could not write {} with laspy; skipping it", dst.display());
                    continue;
                }
            }
            files.push(dst);
        }
    }
    let shared = workspace_root().join("..").join("shared").join("data");
    if shared.is_dir() {
        for rel in [
            "pcl/bun0.pcd",
            "pcl/milk_color.pcd",
            "autzen/autzen_trim.las",
            "autzen/autzen_trim.laz",
            "laspy/append-bug.laz",
            "brighton/model.laz",
        ] {
            files.push(shared.join(rel));
        }
    } else {
        eprintln!("../shared/data not found: generated files only");
    }

    let mut table = String::from(
        "| file | format | points | skyloc 1T Mpt/s | skyloc 2T Mpt/s | reference | ref 1T Mpt/s | ref 2T Mpt/s | skyloc/ref (1T, 2T) |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for file in &files {
        let format = format_of(file);
        let name = file
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        eprintln!("measuring {name}");
        let ours: Vec<Measure> = THREADS
            .iter()
            .map(|&t| skyloc_read(&bin, file, repeat, t))
            .collect::<anyhow::Result<_>>()?;
        let theirs: Vec<Option<Measure>> = match &peers {
            Some(p) => THREADS
                .iter()
                .map(|&t| peer_read(p, &format, file, repeat, t))
                .collect::<anyhow::Result<_>>()?,
            None => vec![None, None],
        };
        let rate = |m: &Measure| m.points as f64 / m.best_s / 1e6;
        let lib = match format.as_str() {
            "ply" | "pcd" => "open3d",
            _ => "laspy+lazrs",
        };
        let cell = |m: &Option<Measure>| {
            m.as_ref()
                .map_or("-".to_string(), |m| format!("{:.1}", rate(m)))
        };
        let ratio = |i: usize| {
            theirs[i].as_ref().map_or("-".to_string(), |t| {
                format!("{:.2}", rate(&ours[i]) / rate(t))
            })
        };
        if let Some(t) = theirs.iter().flatten().next()
            && t.points != ours[0].points
        {
            eprintln!(
                "warning: {name}: skyloc read {} points, the reference {}",
                ours[0].points, t.points
            );
        }
        let _ = writeln!(
            table,
            "| {name} | {format} | {} | {:.1} | {:.1} | {} | {} | {} | {}, {} |",
            ours[0].points,
            rate(&ours[0]),
            rate(&ours[1]),
            if theirs[0].is_some() { lib } else { "-" },
            cell(&theirs[0]),
            cell(&theirs[1]),
            ratio(0),
            ratio(1),
        );
    }
    println!("{table}");
    let report = dir.join("results.md");
    std::fs::write(&report, &table).with_context(|| format!("writing {}", report.display()))?;
    eprintln!("table written to {}", report.display());
    Ok(())
}

/// `bench match`: the skyloc-match example at 1 and 2 threads, then the
/// OpenCV peer on the files it wrote; one Markdown table of both.
fn bench_match(repeat: usize, venv: &Path) -> anyhow::Result<()> {
    let root = workspace_root();
    let dir = root.join("target").join("skyloc").join("bench-match");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let dir_s = dir.to_string_lossy().into_owned();
    let repeat_s = repeat.max(1).to_string();
    let status = Command::new(env!("CARGO"))
        .current_dir(&root)
        .args([
            "build",
            "--release",
            "--quiet",
            "-p",
            "skyloc-match",
            "--example",
            "bench_match",
        ])
        .status()
        .context("building the skyloc-match bench")?;
    if !status.success() {
        bail!("building the skyloc-match bench failed");
    }
    let exe = root
        .join("target")
        .join("release")
        .join("examples")
        .join("bench_match");
    let mut rows: Vec<serde_json::Value> = Vec::new();
    for threads in ["1", "2"] {
        let out = Command::new(&exe)
            .current_dir(&root)
            .env("RAYON_NUM_THREADS", threads)
            // Both minimal solvers: P3P (the default) and the flat-ground
            // homography.
            .args([dir_s.as_str(), repeat_s.as_str(), "p3p,homography"])
            .output()
            .context("running the skyloc-match bench")?;
        if !out.status.success() {
            bail!(
                "skyloc-match bench failed: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        rows.extend(json_lines(&out.stdout));
    }
    let venv = if venv.is_absolute() {
        venv.to_path_buf()
    } else {
        root.join(venv)
    };
    let python = venv.join("bin").join("python");
    if python_can_import(&python, "cv2") {
        let script = root
            .join("crates")
            .join("skyloc-match")
            .join("benches")
            .join("opencv_peer.py");
        let out = Command::new(&python)
            .arg(script)
            .args([dir_s.as_str(), repeat_s.as_str()])
            .output()
            .context("running the OpenCV peer")?;
        if !out.status.success() {
            bail!(
                "OpenCV peer failed: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        rows.extend(json_lines(&out.stdout));
    } else {
        eprintln!(
            "cv2 is not importable from {} (pip install opencv-python-headless numpy there); skyloc only",
            python.display()
        );
    }
    rows.sort_by_key(|r| {
        (
            r["case"].as_str().unwrap_or("").to_string(),
            r["threads"].as_u64().unwrap_or(0),
        )
    });
    let num = |r: &serde_json::Value, k: &str, digits: usize| {
        r[k].as_f64()
            .map_or_else(|| "-".to_string(), |v| format!("{v:.digits$}"))
    };
    let mut md = String::from(
        "| case | implementation | threads | map prep ms | per frame ms | localised | median error | median deg |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in &rows {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} {} | {} |",
            r["case"].as_str().unwrap_or(""),
            r["impl"].as_str().unwrap_or(""),
            r["threads"],
            num(r, "map_ms", 0),
            num(r, "frame_ms", 0),
            r["localised"].as_str().unwrap_or(""),
            num(r, "median_error", 2),
            r["units"].as_str().unwrap_or(""),
            num(r, "median_deg", 2),
        );
    }
    print!("{md}");
    std::fs::write(dir.join("BENCH.md"), &md)
        .with_context(|| format!("writing {}", dir.display()))?;
    Ok(())
}

fn json_lines(bytes: &[u8]) -> Vec<serde_json::Value> {
    String::from_utf8_lossy(bytes)
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

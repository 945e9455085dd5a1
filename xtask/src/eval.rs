//! `cargo xtask eval`: with no arguments, a self-contained evaluation on
//! synthetic inputs generated here (retrieval with planted matches, the
//! rig simulation, a pose set with conditions, trajectory statistics, a
//! leaderboard), written to `target/skyloc/eval/report.md`; with
//! `--json <test.json> --query .. --gallery ..` it forwards to
//! `skyloc eval retrieval`.

use anyhow::{Context as _, bail};
use clap::Args;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::{build_skyloc, skyloc, workspace_root};

/// Arguments of `cargo xtask eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// GTA-UAV-style test JSON (then --query, --query-names, --gallery,
    /// --gallery-names are forwarded to `skyloc eval retrieval`).
    #[arg(long)]
    json: Option<PathBuf>,
    /// Query descriptors (.npy).
    #[arg(long, requires = "json")]
    query: Option<PathBuf>,
    /// Query names.
    #[arg(long, requires = "json")]
    query_names: Option<PathBuf>,
    /// Gallery descriptors (.npy).
    #[arg(long, requires = "json")]
    gallery: Option<PathBuf>,
    /// Gallery names.
    #[arg(long, requires = "json")]
    gallery_names: Option<PathBuf>,
    /// Output folder.
    #[arg(long, default_value = "target/skyloc/eval")]
    out: PathBuf,
    /// Further arguments for `skyloc eval retrieval` (after `--`).
    #[arg(last = true)]
    extra: Vec<String>,
}

/// Synthetic gallery side (tiles per axis, zoom 7).
const GRID: usize = 8;
/// Descriptor dimension.
const DIM: usize = 32;
/// Synthetic queries.
const QUERIES: usize = 60;
/// Tile size at zoom 7 in the GTA-UAV metre frame (0.45 * 24576 / 2^7).
const TILE_M: f64 = 86.4;
/// Synthetic pose frames.
const FRAMES: usize = 60;

/// SplitMix64.
struct Rng(u64);
impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn gauss(&mut self) -> f64 {
        let u = self.uniform().max(f64::MIN_POSITIVE);
        let v = self.uniform();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

/// A little-endian f32 `.npy` (version 1.0).
fn npy_f32(rows: usize, cols: usize, data: &[f32]) -> Vec<u8> {
    let mut header =
        format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({rows}, {cols}), }}");
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

fn write(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

fn normalised(v: Vec<f64>) -> Vec<f64> {
    let n = v
        .iter()
        .map(|x| x * x)
        .sum::<f64>()
        .sqrt()
        .max(f64::MIN_POSITIVE);
    v.into_iter().map(|x| x / n).collect()
}

/// Retrieval inputs: a zoom-7 tile grid with random unit descriptors;
/// each query is a noisy copy of one tile (noise grows with the query
/// index, so R@1 is below 100), located inside that tile.
fn synth_retrieval(dir: &Path) -> anyhow::Result<()> {
    let mut rng = Rng(11);
    let mut gnames = Vec::new();
    let mut gdesc = Vec::new();
    for y in 0..GRID {
        for x in 0..GRID {
            gnames.push(format!("7_0_{x}_{y}.png"));
            gdesc.push(normalised((0..DIM).map(|_| rng.gauss()).collect()));
        }
    }
    let mut qnames = Vec::new();
    let mut qdata = Vec::new();
    let mut records = Vec::new();
    for q in 0..QUERIES {
        let tile = (rng.next_u64() % (GRID * GRID) as u64) as usize;
        let noise = 0.1 + 1.2 * q as f64 / QUERIES as f64;
        let base = &gdesc[tile];
        let v: Vec<f64> = base
            .iter()
            .map(|b| b + noise * rng.gauss() / (DIM as f64).sqrt())
            .collect();
        qdata.extend(normalised(v).into_iter().map(|x| x as f32));
        let (tx, ty) = (tile % GRID, tile / GRID);
        let loc = [
            TILE_M * (tx as f64 + 0.2 + 0.6 * rng.uniform()),
            TILE_M * (ty as f64 + 0.2 + 0.6 * rng.uniform()),
        ];
        let height = 100.0 + 300.0 * rng.uniform();
        let name = format!("drone_{q:03}.png");
        records.push(format!(
            "{{\"drone_img_name\":\"{name}\",\"drone_loc_x_y\":[{:.3},{:.3}],\"pair_pos_sate_img_list\":[\"{}\"],\"drone_metadata\":{{\"height\":{height:.1}}}}}",
            loc[0], loc[1], gnames[tile]
        ));
        qnames.push(name);
    }
    // A record without positive: skipped, counted.
    records.push("{\"drone_img_name\":\"drone_nopos.png\",\"drone_loc_x_y\":[0,0],\"pair_pos_sate_img_list\":[]}".into());
    let gflat: Vec<f32> = gdesc.iter().flatten().map(|&x| x as f32).collect();
    write(
        &dir.join("gallery.npy"),
        &npy_f32(gnames.len(), DIM, &gflat),
    )?;
    write(&dir.join("query.npy"), &npy_f32(QUERIES, DIM, &qdata))?;
    write(&dir.join("gallery.txt"), gnames.join("\n").as_bytes())?;
    write(&dir.join("query.txt"), qnames.join("\n").as_bytes())?;
    write(
        &dir.join("test.json"),
        format!("[\n{}\n]\n", records.join(",\n")).as_bytes(),
    )?;
    Ok(())
}

/// Pose inputs (camera-centre format): a camera on a rising spiral, the
/// estimate with 5 cm noise (nights 4x worse), every 10th frame missing.
fn synth_poses(dir: &Path) -> anyhow::Result<()> {
    let mut rng = Rng(23);
    let (mut gt, mut est, mut cond) = (String::new(), String::new(), String::new());
    for i in 0..FRAMES {
        let a = i as f64 * 0.1;
        let c = [10.0 * a.cos(), 10.0 * a.sin(), 2.0 + 0.05 * i as f64];
        let (qw, qz) = ((a / 2.0).cos(), (a / 2.0).sin());
        let name = format!("frame_{i:03}.jpg");
        let night = i % 3 == 0;
        let _ = writeln!(gt, "{name} {qw} 0 0 {qz} {} {} {}", c[0], c[1], c[2]);
        let _ = writeln!(cond, "{name} {}", if night { "night" } else { "day" });
        if i % 10 == 7 {
            continue;
        }
        let s = if night { 0.2 } else { 0.05 };
        let da = 0.01 * rng.gauss() * if night { 4.0 } else { 1.0 };
        let (ew, ez) = (((a + da) / 2.0).cos(), ((a + da) / 2.0).sin());
        let _ = writeln!(
            est,
            "{name} {ew} 0 0 {ez} {} {} {}",
            c[0] + s * rng.gauss(),
            c[1] + s * rng.gauss(),
            c[2] + s * rng.gauss()
        );
    }
    write(&dir.join("gt_poses.txt"), gt.as_bytes())?;
    write(&dir.join("est_poses.txt"), est.as_bytes())?;
    write(&dir.join("conditions.txt"), cond.as_bytes())?;
    Ok(())
}

/// A small day/night leaderboard with a tie.
fn synth_leaderboard(dir: &Path) -> anyhow::Result<()> {
    let rows = [
        ("A", [80.0, 90.0, 95.0], [40.0, 60.0, 70.0]),
        ("B", [82.0, 91.0, 96.0], [38.0, 58.0, 69.0]),
        ("C", [70.0, 85.0, 92.0], [50.0, 70.0, 80.0]),
        ("D", [70.0, 85.0, 92.0], [50.0, 70.0, 80.0]),
        ("E", [60.0, 75.0, 85.0], [30.0, 45.0, 60.0]),
    ];
    let mut s = String::from("method,condition,t1,t2,t3\n");
    for (m, d, n) in rows {
        let _ = writeln!(s, "{m},day,{},{},{}", d[0], d[1], d[2]);
        let _ = writeln!(s, "{m},night,{},{},{}", n[0], n[1], n[2]);
    }
    write(&dir.join("leaderboard.csv"), s.as_bytes())
}

fn p(path: &Path) -> String {
    path.to_string_lossy().into_owned()
}

/// `cargo xtask eval`.
pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    // The inputs are small: the dev build the tests use (dependencies at
    // opt-level 3) is enough and costs no second build.
    let bin = build_skyloc(crate::Profile::Dev)?;
    let out = if args.out.is_absolute() {
        args.out.clone()
    } else {
        workspace_root().join(&args.out)
    };
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    if let Some(json) = &args.json {
        let (Some(q), Some(qn), Some(g), Some(gn)) = (
            &args.query,
            &args.query_names,
            &args.gallery,
            &args.gallery_names,
        ) else {
            bail!("--json needs --query, --query-names, --gallery and --gallery-names");
        };
        let mut a: Vec<String> = ["eval", "retrieval", "--pairs"]
            .iter()
            .map(ToString::to_string)
            .collect();
        a.extend([
            p(json),
            "--query".into(),
            p(q),
            "--query-names".into(),
            p(qn),
            "--gallery".into(),
            p(g),
            "--gallery-names".into(),
            p(gn),
            "--out".into(),
            p(&out),
        ]);
        a.extend(args.extra.iter().cloned());
        let refs: Vec<&str> = a.iter().map(String::as_str).collect();
        skyloc(&bin, &refs)?;
        eprintln!("report: {}", out.join("report.md").display());
        return Ok(());
    }
    let inputs = out.join("inputs");
    std::fs::create_dir_all(&inputs).with_context(|| format!("creating {}", inputs.display()))?;
    synth_retrieval(&inputs)?;
    synth_poses(&inputs)?;
    synth_leaderboard(&inputs)?;
    let i = |n: &str| p(&inputs.join(n));
    let o = |n: &str| p(&out.join(n));
    let mut runs: Vec<(&str, Vec<String>)> = vec![
        (
            "retrieval",
            vec![
                "eval".into(),
                "retrieval".into(),
                "--pairs".into(),
                i("test.json"),
                "--query".into(),
                i("query.npy"),
                "--query-names".into(),
                i("query.txt"),
                "--gallery".into(),
                i("gallery.npy"),
                "--gallery-names".into(),
                i("gallery.txt"),
                "--altitude-edges".into(),
                "200,300".into(),
                "--title".into(),
                "Synthetic retrieval (planted matches)".into(),
            ],
        ),
        ("rig-sim", vec!["eval".into(), "rig-sim".into()]),
        (
            "pose",
            vec![
                "eval".into(),
                "pose".into(),
                "--gt".into(),
                i("gt_poses.txt"),
                "--est".into(),
                i("est_poses.txt"),
                "--gt-format".into(),
                "center".into(),
                "--est-format".into(),
                "center".into(),
                "--preset".into(),
                "cambridge".into(),
                "--conditions".into(),
                i("conditions.txt"),
                "--title".into(),
                "Synthetic 6-DoF (spiral, day/night)".into(),
            ],
        ),
        (
            "stats",
            vec![
                "eval".into(),
                "stats".into(),
                "--gt".into(),
                i("gt_poses.txt"),
                "--est".into(),
                i("est_poses.txt"),
                "--gt-format".into(),
                "center".into(),
                "--est-format".into(),
                "center".into(),
            ],
        ),
        (
            "rank",
            vec![
                "eval".into(),
                "rank".into(),
                "--leaderboard".into(),
                i("leaderboard.csv"),
            ],
        ),
    ];
    // Seed 004's published 15-method day/night table, where ../shared has it.
    let seed = workspace_root().join("../shared/seeds/004_921b765fbeffcce0.txt");
    if seed.is_file() {
        runs.push((
            "rank-seed004",
            vec![
                "eval".into(),
                "rank".into(),
                "--leaderboard".into(),
                seed.display().to_string(),
            ],
        ));
    } else {
        eprintln!("skipped the seed-004 ranking: {} not found", seed.display());
    }
    let mut md = String::from(
        "# skyloc evaluation on built-in synthetic inputs\n\nGenerated by `cargo xtask eval` (no downloads, no data); inputs in `inputs/`, one folder per command with report.md, report.json and the plots (SVG and PNG).\n\n",
    );
    for (name, mut a) in runs {
        a.push("--out".into());
        a.push(o(name));
        let refs: Vec<&str> = a.iter().map(String::as_str).collect();
        skyloc_quiet(&bin, &refs)?;
        let part = std::fs::read_to_string(out.join(name).join("report.md"))
            .with_context(|| format!("reading the {name} report"))?;
        let _ = writeln!(md, "{part}");
    }
    let report = out.join("report.md");
    write(&report, md.as_bytes())?;
    eprintln!("report: {}", report.display());
    Ok(())
}

/// Runs skyloc with stdout discarded (the report is read from --out).
fn skyloc_quiet(bin: &Path, args: &[&str]) -> anyhow::Result<()> {
    eprintln!("$ skyloc {}", args.join(" "));
    let out = std::process::Command::new(bin)
        .args(args)
        .output()
        .with_context(|| format!("running {}", bin.display()))?;
    if !out.status.success() {
        bail!(
            "skyloc {} failed ({}): {}",
            args.join(" "),
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
    }
    Ok(())
}

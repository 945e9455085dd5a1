//! `skyloc register` and `skyloc merge`: point-cloud registration with
//! skyloc-icp.
//!
//! Transforms map source points into the target frame, `y = s R x + t`.
//! `T.json` holds the 4x4 matrix (row-major, scale folded into the rotation
//! block), the scale, the rotation as a scalar-first quaternion, the
//! translation and the registration result fields.

use crate::BadInput;
use anyhow::Context as _;
use clap::{Args, ValueEnum};
use serde::{Deserialize, Serialize};
use skyloc_core::fsutil;
use skyloc_core::pointcloud::PointCloud;
use skyloc_core::pose::Sim3;
use skyloc_icp::global::{GlobalParams, GlobalResult, register_global};
use skyloc_icp::merge::{merge_clouds, transform_cloud};
use skyloc_icp::{IcpParams, IcpResult, Method, Target, register};
use skyloc_io::pointcloud::{self, WriteOptions};
use std::path::{Path, PathBuf};

/// Global-step voxel size as a fraction of the target's bounding-box
/// diagonal, when `--voxel` is not given.
const DEFAULT_VOXEL_FRACTION: f64 = 0.02;
/// Max correspondence distance as a multiple of the voxel size, when
/// `--max-distance` is not given.
const DEFAULT_MAX_DISTANCE_VOXELS: f64 = 3.0;
/// ICP iterations used by `skyloc merge` when it registers the maps itself.
const MERGE_MAX_ITERATIONS: usize = 64;

/// Registration methods on the command line.
#[derive(Debug, Clone, Copy, ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MethodArg {
    /// Point-to-point (closed form, Umeyama).
    Point,
    /// Point-to-plane (Gauss-Newton).
    Plane,
    /// Generalised ICP (plane-to-plane).
    Gicp,
}

/// Arguments of `skyloc register`.
#[derive(Debug, Args)]
pub struct RegisterArgs {
    /// The cloud to move.
    pub source: PathBuf,
    /// The fixed cloud.
    pub target: PathBuf,
    /// Registration method.
    #[arg(long, value_enum, default_value_t = MethodArg::Gicp)]
    pub method: MethodArg,
    /// Estimate a scale too (Sim(3)), for monocular maps.
    #[arg(long)]
    pub sim3: bool,
    /// Initial transform: a T.json written by `skyloc register`, or any
    /// JSON object with a 4x4 `matrix`.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// Run the global step first (FPFH + RANSAC) for an unknown initial pose.
    #[arg(long)]
    pub global: bool,
    /// Voxel size for the global step (default: 2 % of the target's
    /// bounding-box diagonal).
    #[arg(long)]
    pub voxel: Option<f64>,
    /// Max correspondence distance (default: 3 voxels).
    #[arg(long)]
    pub max_distance: Option<f64>,
    /// Max ICP iterations.
    #[arg(long, default_value_t = 64)]
    pub max_iterations: usize,
    /// Seed of the global step.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output T.json.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Also write the source moved into the target frame.
    #[arg(long)]
    pub aligned: Option<PathBuf>,
}

/// Arguments of `skyloc merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// The second vehicle's map (moved).
    pub source: PathBuf,
    /// The first vehicle's map (defines the frame).
    pub target: PathBuf,
    /// A T.json from `skyloc register` (source to target); without it the
    /// clouds are registered here with the global step + GICP (`--sim3`
    /// for monocular maps).
    #[arg(long)]
    pub transform: Option<PathBuf>,
    /// Estimate a scale when registering here.
    #[arg(long)]
    pub sim3: bool,
    /// The merged cloud.
    #[arg(short, long)]
    pub output: PathBuf,
}

/// What `T.json` holds.
#[derive(Debug, Serialize, Deserialize)]
pub struct TransformFile {
    /// Row-major 4x4 matrix mapping source to target: `[sR t; 0 1]`.
    pub matrix: [[f64; 4]; 4],
    /// Scale `s` (1 for rigid).
    #[serde(default = "one")]
    pub scale: f64,
    /// Rotation, scalar-first unit quaternion.
    #[serde(default)]
    pub rotation_wxyz: Option<[f64; 4]>,
    /// Translation.
    #[serde(default)]
    pub translation: Option<[f64; 3]>,
    /// Registration result, when written by `skyloc register`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub result: Option<ResultFields>,
}

fn one() -> f64 {
    1.0
}

/// The registration result fields of `T.json`.
#[derive(Debug, Serialize, Deserialize)]
pub struct ResultFields {
    /// Method used.
    pub method: String,
    /// Whether a scale was estimated.
    pub sim3: bool,
    /// Fraction of source points with a correspondence.
    pub fitness: f64,
    /// RMSE of the inlier correspondences (cloud units).
    pub inlier_rmse: f64,
    /// Number of correspondences.
    pub correspondences: usize,
    /// ICP iterations.
    pub iterations: usize,
    /// Which stopping criterion fired.
    pub stop_reason: String,
    /// Whether ICP converged.
    pub converged: bool,
    /// Max correspondence distance used.
    pub max_correspondence_distance: f64,
    /// Global-step inliers and hypotheses, when `--global` ran.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub global_inliers: Option<usize>,
    /// Source and target files.
    pub source: String,
    /// Target file.
    pub target: String,
}

fn read_transform(path: &Path) -> anyhow::Result<Sim3> {
    let text = fsutil::read_text(path)?;
    let file: TransformFile = serde_json::from_str(&text).map_err(|e| {
        BadInput(format!(
            "{}: line {}: not a transform file: {e}",
            path.display(),
            e.line()
        ))
    })?;
    Sim3::from_matrix4(&file.matrix).map_err(|e| {
        BadInput(format!(
            "{}: `matrix` is not a similarity: {e}",
            path.display()
        ))
        .into()
    })
}

fn diagonal(cloud: &PointCloud) -> f64 {
    cloud.bounds().map_or(1.0, |b| {
        let s = b.size();
        (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt()
    })
}

struct Outcome {
    icp: IcpResult,
    global: Option<GlobalResult>,
    max_distance: f64,
}

/// How to register (from the command line).
#[derive(Debug, Clone, Copy)]
struct Settings {
    method: Method,
    sim3: bool,
    global: bool,
    voxel: Option<f64>,
    max_distance: Option<f64>,
    max_iterations: usize,
    seed: u64,
}

fn run_registration(
    source: &PointCloud,
    target: &PointCloud,
    settings: &Settings,
    init: Option<&Sim3>,
) -> anyhow::Result<Outcome> {
    let Settings {
        method,
        sim3,
        global,
        voxel,
        max_distance,
        max_iterations,
        seed,
    } = *settings;
    let voxel = voxel.unwrap_or_else(|| DEFAULT_VOXEL_FRACTION * diagonal(target));
    if !(voxel > 0.0 && voxel.is_finite()) {
        return Err(BadInput(format!("--voxel must be > 0 (got {voxel})")).into());
    }
    let max_distance = max_distance.unwrap_or(DEFAULT_MAX_DISTANCE_VOXELS * voxel);
    let params = IcpParams {
        with_scale: sim3,
        max_correspondence_distance: max_distance,
        max_iterations,
        ..IcpParams::new(method)
    };
    if global {
        let gp = GlobalParams {
            with_scale: sim3,
            seed,
            ..GlobalParams::from_voxel(voxel)
        };
        let (g, icp) = register_global(&source.positions, &target.positions, &gp, &params)?;
        Ok(Outcome {
            icp,
            global: Some(g),
            max_distance,
        })
    } else {
        let tgt = Target::from_cloud(target, &params.target_options())?;
        let icp = register(&source.positions, &tgt, &params, init)?;
        Ok(Outcome {
            icp,
            global: None,
            max_distance,
        })
    }
}

fn method_of(arg: MethodArg) -> Method {
    match arg {
        MethodArg::Point => Method::PointToPoint,
        MethodArg::Plane => Method::PointToPlane,
        MethodArg::Gicp => Method::Gicp,
    }
}

/// `skyloc register`.
pub fn register_cmd(args: RegisterArgs) -> anyhow::Result<()> {
    let source = pointcloud::read(&args.source)?;
    let target = pointcloud::read(&args.target)?;
    let init = args.init.as_deref().map(read_transform).transpose()?;
    let settings = Settings {
        method: method_of(args.method),
        sim3: args.sim3,
        global: args.global,
        voxel: args.voxel,
        max_distance: args.max_distance,
        max_iterations: args.max_iterations,
        seed: args.seed,
    };
    let out = run_registration(&source, &target, &settings, init.as_ref()).with_context(|| {
        format!(
            "registering {} to {}",
            args.source.display(),
            args.target.display()
        )
    })?;
    let r = &out.icp;
    let q = r.transform.rotation();
    let file = TransformFile {
        matrix: r.matrix,
        scale: r.scale,
        rotation_wxyz: Some([q.w(), q.x(), q.y(), q.z()]),
        translation: Some(r.transform.translation()),
        result: Some(ResultFields {
            method: format!("{:?}", args.method).to_ascii_lowercase(),
            sim3: args.sim3,
            fitness: r.fitness,
            inlier_rmse: r.inlier_rmse,
            correspondences: r.correspondences,
            iterations: r.iterations,
            stop_reason: format!("{:?}", r.stop_reason),
            converged: r.converged,
            max_correspondence_distance: out.max_distance,
            global_inliers: out.global.as_ref().map(|g| g.inliers),
            source: args.source.display().to_string(),
            target: args.target.display().to_string(),
        }),
    };
    let json = serde_json::to_string_pretty(&file)?;
    fsutil::write_bytes_atomic(&args.output, json.as_bytes())?;
    if let Some(aligned) = &args.aligned {
        let moved = transform_cloud(&source, &r.transform);
        pointcloud::write(aligned, &moved, &WriteOptions::default())?;
    }
    eprintln!(
        "{}: fitness {:.4}, inlier RMSE {:.6}, {} iterations ({:?}), scale {:.6} -> {}",
        if r.converged {
            "converged"
        } else {
            "NOT converged"
        },
        r.fitness,
        r.inlier_rmse,
        r.iterations,
        r.stop_reason,
        r.scale,
        args.output.display()
    );
    Ok(())
}

/// `skyloc merge`.
pub fn merge_cmd(args: MergeArgs) -> anyhow::Result<()> {
    let source = pointcloud::read(&args.source)?;
    let target = pointcloud::read(&args.target)?;
    let transform = match &args.transform {
        Some(path) => read_transform(path)?,
        None => {
            let settings = Settings {
                method: Method::Gicp,
                sim3: args.sim3,
                global: true,
                voxel: None,
                max_distance: None,
                max_iterations: MERGE_MAX_ITERATIONS,
                seed: 0,
            };
            let out = run_registration(&source, &target, &settings, None)?;
            if !out.icp.converged {
                eprintln!(
                    "warning: registration did not converge ({:?})",
                    out.icp.stop_reason
                );
            }
            out.icp.transform
        }
    };
    let merged = merge_clouds(&source, &target, &transform);
    pointcloud::write(&args.output, &merged, &WriteOptions::default())?;
    eprintln!(
        "merged {} + {} points into {}",
        target.len(),
        source.len(),
        args.output.display()
    );
    Ok(())
}

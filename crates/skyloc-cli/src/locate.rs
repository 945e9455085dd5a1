//! `skyloc locate`: one camera frame against a georeferenced map picture
//! and its elevation (skyloc-match), without depth and without GNSS.
//!
//! `POSE.json` holds the world-to-camera pose (`q` as `[w, x, y, z]`, `t`),
//! the camera `centre` in the map's coordinates, the match counts, the
//! reprojection error and uncertainty, and `status` (`localised` or
//! `failed` with a `reason`). A frame that cannot be localised exits 0
//! with `"status": "failed"`; bad input exits 2 and writes nothing.

use crate::BadInput;
use anyhow::Context as _;
use clap::Args;
use serde::Serialize;
use skyloc_core::camera::{BrownDistortion, Intrinsics};
use skyloc_core::fsutil;
use skyloc_io::raster::{read_f32, read_u8};
use skyloc_match::learned::{LearnedDetector, LearnedParams};
use skyloc_match::{
    Detector, Elevation, LocateParams, LocateResult, MapImage, MapParams, Prior, locate_with,
};
use skyloc_report::figures::{MatchLine, matches_picture, write_png};
use std::path::{Path, PathBuf};

/// Height of the `--matches-png` picture, pixels.
const MATCHES_PICTURE_HEIGHT: u32 = 600;

/// Arguments of `skyloc locate`.
#[derive(Debug, Args)]
pub struct LocateArgs {
    /// The frame (PNG, JPEG, TIFF).
    pub image: PathBuf,
    /// The map picture: a GeoTIFF, or an image with a world file beside it.
    #[arg(long)]
    pub ortho: PathBuf,
    /// The map's surface model (GeoTIFF, same CRS as the map).
    #[arg(long, conflicts_with = "ground_height")]
    pub dsm: Option<PathBuf>,
    /// A constant ground height, when there is no DSM.
    #[arg(long, allow_hyphen_values = true)]
    pub ground_height: Option<f64>,
    /// The frame's camera: JSON with width, height, fx, fy, cx, cy (pixels)
    /// and optional k1, k2.
    #[arg(long)]
    pub camera: PathBuf,
    /// A position prior (map x,y), e.g. dead reckoning after GNSS loss.
    #[arg(long, value_parser = parse_xy, allow_hyphen_values = true, requires = "prior_radius")]
    pub prior_xy: Option<[f64; 2]>,
    /// How far from the prior the camera can be (map units).
    #[arg(long, requires = "prior_xy")]
    pub prior_radius: Option<f64>,
    /// Where to write the pose.
    #[arg(short, long)]
    pub out: PathBuf,
    /// Also draw the matches (frame left, map right; verified green).
    #[arg(long)]
    pub matches_png: Option<PathBuf>,
    /// Keypoints kept on the frame.
    #[arg(long, default_value_t = LocateParams::default().sift.max_features)]
    pub max_features: usize,
    /// Lowe's ratio.
    #[arg(long, default_value_t = LocateParams::default().matching.ratio)]
    pub ratio: f32,
    /// Inlier threshold of the pose, pixels.
    #[arg(long, default_value_t = LocateParams::default().ransac.threshold_px)]
    pub threshold_px: f64,
    /// Seed of the robust estimator.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A keypoint network (ONNX with the `keypoints` contract of
    /// docs/MATCH.md, e.g. a SuperPoint export, or `skyloc generate
    /// keypoint-model`) instead of the built-in SIFT, for map and frame.
    #[arg(long, value_name = "MODEL.onnx")]
    pub keypoint_model: Option<PathBuf>,
    /// Minimal solver of the robust estimator: `p3p` (any relief),
    /// `homography` (four points on the fitted ground plane: flat ground),
    /// `auto` (the homography when the lifted points lie within 1 % of
    /// their extent from a plane).
    #[arg(long, value_enum, default_value_t = SolverArg::P3p)]
    pub solver: SolverArg,
}

/// `--solver` values.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum SolverArg {
    /// Grunert's P3P.
    P3p,
    /// Plane-to-image homography, decomposed with the intrinsics.
    Homography,
    /// The homography over flat ground, else P3P.
    Auto,
}

impl From<SolverArg> for skyloc_match::MinimalSolver {
    fn from(a: SolverArg) -> Self {
        match a {
            SolverArg::P3p => Self::P3p,
            SolverArg::Homography => Self::Homography,
            SolverArg::Auto => Self::Auto,
        }
    }
}

fn parse_xy(s: &str) -> Result<[f64; 2], String> {
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != 2 {
        return Err(format!("{s:?}: expected X,Y"));
    }
    let x = parts[0]
        .trim()
        .parse::<f64>()
        .map_err(|e| format!("{s:?}: {e}"))?;
    let y = parts[1]
        .trim()
        .parse::<f64>()
        .map_err(|e| format!("{s:?}: {e}"))?;
    if !(x.is_finite() && y.is_finite()) {
        return Err(format!("{s:?}: not finite"));
    }
    Ok([x, y])
}

/// `CAMERA.json`: the flight format's camera record
/// ([`skyloc_io::flight::FlightCamera`]).
fn read_camera(path: &Path) -> anyhow::Result<(Intrinsics, BrownDistortion)> {
    let text = fsutil::read_text(path)?;
    let cam: skyloc_io::flight::FlightCamera = serde_json::from_str(&text)
        .map_err(|e| BadInput(format!("{}: not a camera file ({e})", path.display())))?;
    let k = cam
        .intrinsics()
        .map_err(|e| BadInput(format!("{}: {e}", path.display())))?;
    if !(cam.k1.is_finite() && cam.k2.is_finite()) {
        return Err(BadInput(format!("{}: k1, k2 must be finite", path.display())).into());
    }
    Ok((k, cam.distortion()))
}

/// The written pose file.
#[derive(Debug, Serialize)]
struct PoseFile<'a> {
    status: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    reason: Option<String>,
    /// World-to-camera rotation `[w, x, y, z]`.
    q: Option<[f64; 4]>,
    /// World-to-camera translation.
    t: Option<[f64; 3]>,
    /// Camera centre in map coordinates.
    centre: Option<[f64; 3]>,
    inliers: usize,
    matches: usize,
    frame_keypoints: usize,
    map_keypoints: usize,
    reprojection_rmse_px: Option<f64>,
    position_sigma: Option<f64>,
    rotation_sigma_deg: Option<f64>,
    crs: Option<&'a skyloc_core::crs::Crs>,
    image: String,
    ortho: String,
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// Runs `skyloc locate`.
pub fn run(args: LocateArgs) -> anyhow::Result<()> {
    let (intrinsics, distortion) = read_camera(&args.camera)?;
    let frame = read_u8(&args.image)?;
    if frame.width != intrinsics.width as usize || frame.height != intrinsics.height as usize {
        return Err(BadInput(format!(
            "{}: the camera is for {} x {} pixels but {} is {} x {}",
            args.camera.display(),
            intrinsics.width,
            intrinsics.height,
            args.image.display(),
            frame.width,
            frame.height
        ))
        .into());
    }
    let ortho = read_u8(&args.ortho)?;
    if ortho.geo.is_none() {
        return Err(BadInput(format!(
            "{}: the map has no georeference (no GeoTIFF tags, no world file beside it)",
            args.ortho.display()
        ))
        .into());
    }
    if ortho
        .crs
        .as_ref()
        .is_none_or(skyloc_core::crs::Crs::is_empty)
    {
        eprintln!(
            "skyloc: warning: {} states no CRS: its coordinates are taken as a local metric frame",
            args.ortho.display()
        );
    }
    let elevation = match (&args.dsm, args.ground_height) {
        (Some(path), _) => Elevation::Surface(read_f32(path)?),
        (None, Some(z)) if z.is_finite() => Elevation::Constant(z),
        (None, Some(z)) => return Err(BadInput(format!("--ground-height {z}: not finite")).into()),
        (None, None) => {
            return Err(BadInput(
                "give the map's elevation: --dsm DSM.tif or --ground-height Z".into(),
            )
            .into());
        }
    };
    let mut params = LocateParams::default();
    params.sift.max_features = args.max_features;
    params.matching.ratio = args.ratio;
    params.ransac.threshold_px = args.threshold_px;
    params.ransac.seed = args.seed;
    params.ransac.solver = args.solver.into();
    params.prior = match (args.prior_xy, args.prior_radius) {
        (Some(xy), Some(radius)) => Some(Prior { xy, radius }),
        _ => None,
    };
    let learned = args
        .keypoint_model
        .as_deref()
        .map(|m| {
            let p = LearnedParams {
                max_keypoints: args.max_features,
                ..LearnedParams::default()
            };
            LearnedDetector::load(m, &skyloc_nn::InferOptions::default(), p)
                .map_err(|e| BadInput(format!("{}: {e}", m.display())))
        })
        .transpose()?;
    let detector: &dyn Detector = match &learned {
        Some(d) => d,
        None => &params.sift,
    };
    let map = MapImage::with_detector(&ortho, &elevation, &MapParams::default(), detector)
        .map_err(|e| {
            BadInput(format!(
                "{}: {e}",
                args.dsm.as_deref().unwrap_or(&args.ortho).display()
            ))
        })?;
    let result = locate_with(&frame, &intrinsics, &distortion, &map, &params, detector)
        .map_err(|e| BadInput(format!("{}: {e}", args.image.display())))?;
    report(&result);
    if let Some(png) = &args.matches_png {
        draw(&args.image, &args.ortho, &result, png)?;
    }
    let file = PoseFile {
        status: if result.pose.is_some() {
            "localised"
        } else {
            "failed"
        },
        reason: result.failure.as_ref().map(ToString::to_string),
        q: result.pose.map(|p| p.rotation.to_array()),
        t: result.pose.map(|p| p.translation),
        centre: result.centre(),
        inliers: result.inliers,
        matches: result.matches,
        frame_keypoints: result.frame_keypoints,
        map_keypoints: result.map_keypoints,
        reprojection_rmse_px: finite(result.rmse_px),
        position_sigma: finite(result.position_sigma),
        rotation_sigma_deg: finite(result.rotation_sigma_deg),
        crs: map.crs.as_ref(),
        image: args.image.display().to_string(),
        ortho: args.ortho.display().to_string(),
    };
    let json = serde_json::to_string_pretty(&file)? + "\n";
    if let Some(dir) = args.out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    fsutil::write_bytes_atomic(&args.out, json.as_bytes())?;
    Ok(())
}

fn report(r: &LocateResult) {
    match (&r.pose, &r.failure) {
        (Some(p), _) => {
            let c = p.camera_center();
            eprintln!(
                "localised: centre ({:.2}, {:.2}, {:.2}), {} inliers of {} matches, {:.2} px RMSE, sigma {:.2} / {:.2} deg",
                c[0],
                c[1],
                c[2],
                r.inliers,
                r.matches,
                r.rmse_px,
                r.position_sigma,
                r.rotation_sigma_deg
            );
        }
        (None, Some(f)) => eprintln!("failed: {f} ({} matches, {} inliers)", r.matches, r.inliers),
        (None, None) => eprintln!("failed"),
    }
}

fn draw(image: &Path, ortho: &Path, r: &LocateResult, png: &Path) -> anyhow::Result<()> {
    let left = skyloc_report::figures::read_rgb(image)?;
    let right = skyloc_report::figures::read_rgb(ortho)?;
    let lines: Vec<MatchLine> = r
        .correspondences
        .iter()
        .map(|c| MatchLine {
            left: c.frame,
            right: c.map,
            inlier: c.inlier,
        })
        .collect();
    let pic = matches_picture(&left, &right, &lines, MATCHES_PICTURE_HEIGHT)?;
    write_png(&pic, png)?;
    Ok(())
}

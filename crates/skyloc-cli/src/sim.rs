//! `skyloc sim`: procedural or real scenes, simulated flights.

use clap::{Args, Subcommand, ValueEnum};
use skyloc_sim::output::{FlightParams, MapExportParams, export_map, write_flight};
use skyloc_sim::procedural::{ProceduralParams, ProceduralScene};
use skyloc_sim::real::{OutsideElevation, RealElevation, RealScene, RealSceneParams};
use skyloc_sim::scene::Scene;
use std::path::PathBuf;

#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// Write a scene's map (ortho, DSM, labels as GeoTIFF mosaics) and its
    /// parameters to a folder.
    Scene {
        #[command(flatten)]
        scene: SceneArgs,
        /// Output folder.
        #[arg(short, long)]
        output: PathBuf,
    },
    /// Render a flight over a scene into a flight folder (images, depth,
    /// labels, clouds, night variants, captions, priors, map).
    Flight(FlightArgs),
    /// Write priors for a flight's frames to a pose file (`name qw qx qy qz
    /// tx ty tz`, for `skyloc localize --priors`): the GNSS/IMU noise model
    /// of the simulator plus an optional dead-reckoning drift after GNSS
    /// loss (growing linearly to `--drift` metres at the last frame).
    Priors(PriorsArgs),
    /// Add a degraded variant to a flight (every frame's image through a
    /// preset or a JSON chain of degradations): another season, cloud
    /// shadows, blur, haze, low light. `skyloc localize --variant NAME`
    /// then localises it.
    Degrade(DegradeArgs),
}

/// Arguments of `skyloc sim degrade`.
#[derive(Debug, Args)]
pub struct DegradeArgs {
    /// Flight folder (its flight.json is rewritten last).
    flight: PathBuf,
    /// Name of the variant (a folder under variants/).
    #[arg(long)]
    variant: String,
    /// A preset: night, evening, dark-night, autumn, winter,
    /// cloud-shadows, blur, haze, appearance (autumn + cloud shadows +
    /// blur).
    #[arg(long, conflicts_with = "chain", required_unless_present = "chain")]
    preset: Option<String>,
    /// The chain as JSON, e.g. '[{"kind":"season","saturation":0.5}]'.
    /// Kinds: low_light, drop, shrink, salt_pepper, motion_blur, haze,
    /// season, cloud_shadow; their fields are those of skyloc_sim::degrade's
    /// parameter structs (missing fields take the defaults).
    #[arg(long)]
    chain: Option<String>,
    /// Seed of the random degradations (frame i uses seed + i).
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// Arguments of `skyloc sim priors`.
#[derive(Debug, Args)]
pub struct PriorsArgs {
    /// Flight folder (holds flight.json with the true poses and times).
    flight: PathBuf,
    /// Output pose file.
    #[arg(short, long)]
    output: PathBuf,
    /// Horizontal drift at the last frame, metres (0: GNSS-grade noise only).
    #[arg(long, default_value_t = 0.0, value_name = "METRES")]
    drift: f64,
    /// Random-walk step of the drift direction per frame, degrees.
    #[arg(long, default_value_t = skyloc_sim::trajectory::DEFAULT_DRIFT_HEADING_WALK_DEG)]
    drift_walk: f64,
    /// No GNSS/IMU noise (the drift alone moves the truth).
    #[arg(long)]
    no_noise: bool,
    /// Seed of the noise and drift streams.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

/// Which scene: procedural (default) or a real ortho + elevation.
#[derive(Debug, Args)]
pub struct SceneArgs {
    /// Seed of the procedural scene.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Procedural scene size, metres (square).
    #[arg(long, default_value_t = 3000.0)]
    size: f64,
    /// Procedural scene ground sample distance, metres per pixel.
    #[arg(long, default_value_t = 0.5)]
    gsd: f64,
    /// A real ortho raster (GeoTIFF, or JPEG/PNG with a world file);
    /// repeat for a mosaic. Switches to a real scene.
    #[arg(long)]
    ortho: Vec<PathBuf>,
    /// DSM raster(s) for the real scene.
    #[arg(long)]
    dsm: Vec<PathBuf>,
    /// A point cloud gridded to the DSM of the real scene.
    #[arg(long)]
    cloud: Option<PathBuf>,
    /// Cell of the cloud's DSM, metres.
    #[arg(long, default_value_t = 2.0)]
    cloud_cell: f64,
    /// The real scene's CRS as a WKT file, when its rasters do not state it
    /// (e.g. a JPEG + world file without .prj).
    #[arg(long)]
    crs_wkt: Option<PathBuf>,
    /// The real scene's CRS as an EPSG code.
    #[arg(long, conflicts_with = "crs_wkt")]
    epsg: Option<u32>,
    /// Elevation where the DSM / cloud has no data: `ground` (its 5th
    /// percentile) or a constant in metres. The real scene then covers the
    /// whole ortho instead of only where the elevation has data.
    #[arg(long, value_parser = parse_outside, requires = "ortho", allow_negative_numbers = true)]
    outside_elevation: Option<OutsideElevation>,
}

/// `ground` or a finite number of metres.
fn parse_outside(s: &str) -> Result<OutsideElevation, String> {
    if s == "ground" {
        return Ok(OutsideElevation::Ground);
    }
    match s.parse::<f64>() {
        Ok(z) if z.is_finite() => Ok(OutsideElevation::Constant(z)),
        _ => Err(format!("expected `ground` or metres, got `{s}`")),
    }
}

impl SceneArgs {
    fn open(&self) -> anyhow::Result<(Box<dyn Scene>, serde_json::Value)> {
        if self.ortho.is_empty() {
            let params = ProceduralParams {
                seed: self.seed,
                size_m: [self.size, self.size],
                gsd: self.gsd,
                ..ProceduralParams::default()
            };
            let record = serde_json::json!({"procedural": &params});
            return Ok((Box::new(ProceduralScene::new(params)?), record));
        }
        let elevation = if let Some(cloud) = &self.cloud {
            RealElevation::Cloud {
                path: cloud.clone(),
                cell_m: self.cloud_cell,
            }
        } else if !self.dsm.is_empty() {
            RealElevation::Dsm(self.dsm.clone())
        } else {
            return Err(crate::BadInput(
                "a real scene needs --dsm or --cloud for its elevation".into(),
            )
            .into());
        };
        let crs = match (&self.crs_wkt, self.epsg) {
            (Some(path), _) => Some(skyloc_core::crs::Crs::from_wkt(
                skyloc_core::fsutil::read_text(path)?,
            )),
            (None, Some(code)) => Some(skyloc_core::crs::Crs::from_epsg(code)),
            (None, None) => None,
        };
        let params = RealSceneParams {
            ortho: self.ortho.clone(),
            elevation,
            crs,
            outside: self.outside_elevation,
            ..RealSceneParams::default()
        };
        let record = serde_json::json!({
            "real": {
                "ortho": self.ortho,
                "dsm": self.dsm,
                "cloud": self.cloud,
                "cloud_cell_m": self.cloud_cell,
                "outside_elevation": self.outside_elevation,
            }
        });
        Ok((Box::new(RealScene::open(&params)?), record))
    }
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum TrajectoryArg {
    /// GTA-UAV-like random sampling (altitude 100-600 m, pitch around nadir).
    Random,
    /// Lawn-mower survey over the scene.
    Survey,
}

#[derive(Debug, Args)]
pub struct FlightArgs {
    #[command(flatten)]
    scene: SceneArgs,
    /// Output flight folder.
    #[arg(short, long)]
    output: PathBuf,
    /// Trajectory kind.
    #[arg(long, value_enum, default_value_t = TrajectoryArg::Random)]
    trajectory: TrajectoryArg,
    /// Frames (random sampling).
    #[arg(long, default_value_t = 50)]
    frames: usize,
    /// Survey altitude above ground, metres.
    #[arg(long, default_value_t = 120.0)]
    altitude: f64,
    /// Lowest altitude above ground of random views, metres (GTA-UAV: 100).
    #[arg(long, default_value_t = 100.0)]
    min_altitude: f64,
    /// Highest altitude above ground of random views, metres (GTA-UAV: 600;
    /// footprints must fit in the scene, so the default scene uses less).
    #[arg(long, default_value_t = 300.0)]
    max_altitude: f64,
    /// Image width and height, pixels.
    #[arg(long, num_args = 2, default_values_t = [512u32, 384])]
    size_px: Vec<u32>,
    /// Horizontal field of view, degrees.
    #[arg(long, default_value_t = 60.0)]
    hfov: f64,
    /// Also simulate a LiDAR scan per frame.
    #[arg(long)]
    lidar: bool,
    /// Seed of the flight (trajectory, noise, degradations).
    #[arg(long, default_value_t = 1)]
    flight_seed: u64,
}

pub fn run(cmd: SimCommand) -> anyhow::Result<()> {
    match cmd {
        SimCommand::Scene { scene, output } => {
            let (scene, record) = scene.open()?;
            let files = export_map(scene.as_ref(), &output, &MapExportParams::default())?;
            let mut text = serde_json::to_string_pretty(&serde_json::json!({
                "scene": record,
                "gsd": files.gsd,
                "size_px": [files.size_px.0, files.size_px.1],
                "ortho": files.ortho,
                "dsm": files.dsm,
                "labels": files.labels,
            }))?;
            text.push('\n');
            skyloc_core::fsutil::write_bytes_atomic(&output.join("scene.json"), text.as_bytes())?;
            eprintln!(
                "wrote a {} x {} px map ({} tiles) to {}",
                files.size_px.0,
                files.size_px.1,
                files.ortho.len(),
                output.display()
            );
        }
        SimCommand::Flight(args) => flight(args)?,
        SimCommand::Priors(args) => priors(&args)?,
        SimCommand::Degrade(args) => degrade(&args)?,
    }
    Ok(())
}

fn flight(args: FlightArgs) -> anyhow::Result<()> {
    let (scene, scene_record) = args.scene.open()?;
    let [w, h] = [
        args.size_px.first().copied().unwrap_or(512),
        args.size_px.get(1).copied().unwrap_or(384),
    ];
    let mut params = FlightParams::standard()?;
    params.camera = skyloc_core::camera::Intrinsics::from_fov(w, h, args.hfov)?;
    params.seed = args.flight_seed;
    if args.lidar {
        params.lidar = Some(skyloc_sim::lidar::LidarParams::default());
    }
    let (trajectory, traj_record) = match args.trajectory {
        TrajectoryArg::Random => {
            let p = skyloc_sim::trajectory::RandomViewParams {
                n_frames: args.frames,
                altitude_agl_range: [args.min_altitude, args.max_altitude],
                seed: args.flight_seed,
                ..skyloc_sim::trajectory::RandomViewParams::default()
            };
            let t = skyloc_sim::trajectory::random_views(scene.as_ref(), &params.camera, &p)?;
            (t, serde_json::json!({"random": p}))
        }
        TrajectoryArg::Survey => {
            let p = skyloc_sim::trajectory::LawnMowerParams {
                altitude: skyloc_sim::trajectory::AltitudeMode::Agl(args.altitude),
                ..skyloc_sim::trajectory::LawnMowerParams::default()
            };
            let t = skyloc_sim::trajectory::lawn_mower(scene.as_ref(), &params.camera, &p)?;
            (t, serde_json::json!({"survey": p}))
        }
    };
    let total = trajectory.frames.len();
    let bar = indicatif::ProgressBar::new(total as u64);
    let progress = |done: usize, _total: usize| bar.set_position(done as u64);
    let summary = write_flight(
        scene.as_ref(),
        &trajectory,
        &params,
        &args.output,
        serde_json::json!({"scene": scene_record, "trajectory": traj_record}),
        &progress,
    )?;
    bar.finish();
    eprintln!(
        "wrote {} frames ({} skipped) to {}",
        summary.flight.frames.len(),
        summary.skipped.len(),
        args.output.display()
    );
    for (frame, reason) in summary.skipped.iter().take(5) {
        eprintln!("  skipped {frame}: {reason}");
    }
    Ok(())
}

fn priors(args: &PriorsArgs) -> anyhow::Result<()> {
    use skyloc_sim::trajectory::{DriftParams, PriorNoise, TrajectoryFrame};
    let flight = skyloc_io::flight::Flight::read(&args.flight)?;
    let mut frames = Vec::with_capacity(flight.frames.len());
    for f in &flight.frames {
        let pose = f.pose.pose().map_err(|e| {
            crate::BadInput(format!(
                "{}: frame {}: {e}",
                args.flight.join(skyloc_io::flight::FLIGHT_FILE).display(),
                f.name
            ))
        })?;
        frames.push(TrajectoryFrame {
            name: f.name.clone(),
            timestamp: f.timestamp,
            pose,
            altitude_agl: f.height_above_ground.unwrap_or_default(),
        });
    }
    let noise = if args.no_noise {
        PriorNoise::none()
    } else {
        PriorNoise {
            seed: args.seed,
            ..PriorNoise::default()
        }
    };
    let noisy = skyloc_sim::trajectory::prior_poses(&frames, &noise)?;
    let times: Vec<f64> = frames.iter().map(|f| f.timestamp).collect();
    let drift = DriftParams {
        max_horizontal_m: args.drift,
        heading_walk_deg: args.drift_walk,
        seed: args.seed,
    };
    let drifted = skyloc_sim::trajectory::drift_priors(&times, &noisy, &drift)?;
    let text: String = frames
        .iter()
        .zip(&drifted)
        .map(|(f, p)| skyloc_metrics::pose::pose_line(&f.name, p))
        .collect();
    skyloc_core::fsutil::write_bytes_atomic(&args.output, text.as_bytes())?;
    eprintln!(
        "wrote {} priors (drift up to {} m) to {}",
        frames.len(),
        args.drift,
        args.output.display()
    );
    Ok(())
}

fn degrade(args: &DegradeArgs) -> anyhow::Result<()> {
    use skyloc_sim::degrade::{Degradation, PRESETS, preset};
    let chain: Vec<Degradation> = match (&args.preset, &args.chain) {
        (Some(p), _) => preset(p).ok_or_else(|| {
            crate::BadInput(format!(
                "--preset {p:?}: unknown (one of {})",
                PRESETS.join(", ")
            ))
        })?,
        (None, Some(json)) => {
            serde_json::from_str(json).map_err(|e| crate::BadInput(format!("--chain: {e}")))?
        }
        (None, None) => return Err(crate::BadInput("give --preset or --chain".into()).into()),
    };
    let bar = indicatif::ProgressBar::new(0);
    let progress = |done: usize, total: usize| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    };
    let n =
        skyloc_sim::output::add_variant(&args.flight, &args.variant, &chain, args.seed, &progress)?;
    bar.finish_and_clear();
    eprintln!(
        "wrote variant {} of {n} frames to {}",
        args.variant,
        args.flight.join("variants").join(&args.variant).display()
    );
    Ok(())
}

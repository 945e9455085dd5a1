//! Writing scenes and flights to disk: the map of a scene as GeoTIFF
//! mosaics ([`export_map`]) and whole flight folders
//! (`docs/FLIGHT_FORMAT.md`).
//!
//! Maps are written tile by tile, so a scene of any size is exported in
//! bounded memory (one tile of colour, elevation and labels at a time).

use crate::cache::{CacheParams, CachedScene};
use crate::caption::{ViewStats, caption};
use crate::degrade::{Degradation, LowLightParams};
use crate::lidar::{LidarParams, lidar_scan};
use crate::render::{CloudParams, RenderParams, render, visible_cloud};
use crate::scene::{LandCover, Scene, SceneWindow};
use crate::trajectory::{PriorNoise, Trajectory, prior_poses};
use crate::{Error, Result};
use image::ImageEncoder as _;
use skyloc_core::camera::Intrinsics;
use skyloc_core::pose::Pose;
use skyloc_core::raster::Raster;
use skyloc_io::flight::{Flight, FlightCamera, FlightFrame, FlightMap, PoseRecord};
use skyloc_io::pointcloud;
use skyloc_io::raster::geotiff;
use std::collections::BTreeMap;
use std::path::Path;

/// Default side of one exported map tile, pixels.
pub const DEFAULT_MAP_TILE_PX: usize = 2048;
/// Sub-folders of a flight folder's map.
const ORTHO_DIR: &str = "map/ortho";
const DSM_DIR: &str = "map/dsm";
const LABELS_DIR: &str = "map/labels";

/// How to export a scene's map.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MapExportParams {
    /// Pixel size of the exported rasters, metres (`None`: the scene's
    /// native GSD).
    pub gsd: Option<f64>,
    /// Side of one GeoTIFF tile, pixels.
    pub tile_px: usize,
}

impl Default for MapExportParams {
    fn default() -> Self {
        Self {
            gsd: None,
            tile_px: DEFAULT_MAP_TILE_PX,
        }
    }
}

/// The files [`export_map`] wrote, relative to the flight folder, in
/// row-major tile order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MapFiles {
    /// Ortho RGB tiles.
    pub ortho: Vec<String>,
    /// DSM tiles (float32 metres, NaN = no data).
    pub dsm: Vec<String>,
    /// Land-cover tiles (u8), when the scene has labels.
    pub labels: Vec<String>,
    /// Pixel size used.
    pub gsd: f64,
    /// Full mosaic size in pixels `(width, height)`.
    pub size_px: (usize, usize),
}

/// Writes the scene's ortho, DSM and (when known) labels as GeoTIFF
/// mosaics under `<folder>/map/`, tile by tile. Every file is written
/// atomically; the same scene gives identical bytes.
pub fn export_map(scene: &dyn Scene, folder: &Path, params: &MapExportParams) -> Result<MapFiles> {
    let info = scene.info().clone();
    let gsd = params.gsd.unwrap_or(info.gsd);
    if params.tile_px == 0 {
        return Err(Error::params("map tile size must be positive"));
    }
    let tile_m = gsd * params.tile_px as f64;
    let (origin, width, height) = SceneWindow::grid(
        info.min,
        info.max,
        gsd,
        crate::scene::MAX_WINDOW_PIXELS * 64,
    )?;
    let tiles_x = width.div_ceil(params.tile_px);
    let tiles_y = height.div_ceil(params.tile_px);
    for dir in [ORTHO_DIR, DSM_DIR, LABELS_DIR] {
        if dir == LABELS_DIR && !info.has_labels {
            continue;
        }
        let d = folder.join(dir);
        std::fs::create_dir_all(&d).map_err(|e| skyloc_core::Error::io(&d, e))?;
    }
    let mut files = MapFiles {
        gsd,
        size_px: (width, height),
        ..MapFiles::default()
    };
    let options = geotiff::WriteOptions::default();
    for ty in 0..tiles_y {
        for tx in 0..tiles_x {
            // Tile corners on the snapped grid, clipped to the mosaic.
            let x0 = origin[0] + tx as f64 * tile_m;
            let y1 = origin[1] - ty as f64 * tile_m;
            let cols = params.tile_px.min(width - tx * params.tile_px);
            let rows = params.tile_px.min(height - ty * params.tile_px);
            // Request pixel centres only, so the snapped grid is exactly
            // this tile.
            let half = 0.5 * gsd;
            let min = [x0 + half, y1 - rows as f64 * gsd + half];
            let max = [x0 + cols as f64 * gsd - half, y1 - half];
            let window = scene.window(min, max, gsd)?;
            if window.width != cols || window.height != rows {
                return Err(Error::Scene(format!(
                    "scene returned a {} x {} window for a {cols} x {rows} tile",
                    window.width, window.height
                )));
            }
            let name = format!("{ty:03}_{tx:03}.tif");
            let geo = Some(window.geo());
            let crs = info.crs.clone();

            let rgb: Vec<u8> = window.rgb.iter().flatten().copied().collect();
            let mut ortho = Raster::new(cols, rows, 3, rgb)?;
            ortho.geo = geo;
            ortho.crs = crs.clone();
            let rel = format!("{ORTHO_DIR}/{name}");
            geotiff::write_u8(&folder.join(&rel), &ortho, &options)?;
            files.ortho.push(rel);

            let mut dsm = Raster::new(cols, rows, 1, window.elevation.clone())?;
            dsm.geo = geo;
            dsm.crs = crs.clone();
            dsm.nodata = Some(f64::NAN);
            let rel = format!("{DSM_DIR}/{name}");
            geotiff::write_f32(&folder.join(&rel), &dsm, &options)?;
            files.dsm.push(rel);

            if info.has_labels {
                let labels = window
                    .labels
                    .clone()
                    .unwrap_or_else(|| vec![LandCover::Unknown as u8; cols * rows]);
                let mut lab = Raster::new(cols, rows, 1, labels)?;
                lab.geo = geo;
                lab.crs = crs;
                let rel = format!("{LABELS_DIR}/{name}");
                geotiff::write_u8(&folder.join(&rel), &lab, &options)?;
                files.labels.push(rel);
            }
        }
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::SceneInfo;

    /// A 10 m x 6 m scene: colour and height encode the position.
    #[derive(Debug)]
    struct Ramp(SceneInfo);

    impl Scene for Ramp {
        fn info(&self) -> &SceneInfo {
            &self.0
        }
        fn window(&self, min: [f64; 2], max: [f64; 2], gsd: f64) -> Result<SceneWindow> {
            let (origin, width, height) = SceneWindow::grid(min, max, gsd, 1 << 20)?;
            let mut w = SceneWindow {
                origin,
                gsd,
                width,
                height,
                rgb: Vec::new(),
                elevation: Vec::new(),
                labels: Some(Vec::new()),
            };
            for r in 0..height {
                for c in 0..width {
                    let [x, y] = w.pixel_center(c, r);
                    let z = self.height_at(x, y).map_or(f32::NAN, |z| z as f32);
                    w.rgb.push([(x * 10.0) as u8, (y * 10.0) as u8, 7]);
                    w.elevation.push(z);
                    if let Some(l) = w.labels.as_mut() {
                        l.push(if x < 5.0 { 1 } else { 4 });
                    }
                }
            }
            Ok(w)
        }
        fn height_at(&self, x: f64, y: f64) -> Option<f64> {
            self.0.contains(x, y).then_some(x + 2.0 * y)
        }
    }

    #[test]
    fn export_tiles_cover_the_scene_exactly() {
        let scene = Ramp(SceneInfo {
            name: "ramp".into(),
            min: [0.0, 0.0],
            max: [10.0, 6.0],
            gsd: 0.5,
            height_range: (0.0, 22.0),
            crs: None,
            has_labels: true,
        });
        let dir = tempfile::tempdir().unwrap();
        let params = MapExportParams {
            gsd: None,
            tile_px: 8,
        };
        let files = export_map(&scene, dir.path(), &params).unwrap();
        assert_eq!(files.size_px, (20, 12));
        assert_eq!(files.ortho.len(), 3 * 2);
        assert_eq!(files.labels.len(), 6);
        // The bottom-right tile is 4 x 4 px and starts at (8 m, 2 m).
        let last = skyloc_io::raster::read_f32(dir.path().join(&files.dsm[5])).unwrap();
        assert_eq!((last.width, last.height), (4, 4));
        let [x, y] = last.pixel_to_map(0.5, 0.5).unwrap();
        assert!(
            (x - 8.25).abs() < 1e-9 && (y - 1.75).abs() < 1e-9,
            "{x} {y}"
        );
        let z = last.get(0, 0, 0).unwrap();
        assert!((f64::from(z) - (8.25 + 3.5)).abs() < 1e-5);
        let again = tempfile::tempdir().unwrap();
        export_map(&scene, again.path(), &params).unwrap();
        for f in files.ortho.iter().chain(&files.dsm) {
            assert_eq!(
                std::fs::read(dir.path().join(f)).unwrap(),
                std::fs::read(again.path().join(f)).unwrap()
            );
        }
    }
}

// ---------------------------------------------------------------------------
// Flight folders
// ---------------------------------------------------------------------------

/// Sub-folders of a flight folder.
const IMAGES_DIR: &str = "images";
const DEPTH_DIR: &str = "depth";
const CLOUDS_DIR: &str = "clouds";
const FRAME_LABELS_DIR: &str = "labels";
const LIDAR_DIR: &str = "lidar";
const VARIANTS_DIR: &str = "variants";
/// The camera name used in simulated flights.
pub const SIM_CAMERA: &str = "sim";

/// What to write for each frame of a simulated flight.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightParams {
    /// The camera.
    pub camera: Intrinsics,
    /// Rendering.
    pub render: RenderParams,
    /// Write the depth image.
    pub depth: bool,
    /// Write the per-pixel labels (scenes with labels only).
    pub labels: bool,
    /// Write the visible-surface cloud with these parameters.
    pub cloud: Option<CloudParams>,
    /// Write a LiDAR scan from the camera position with these parameters.
    pub lidar: Option<LidarParams>,
    /// Degraded variants by name, each a chain applied to the clean image.
    pub variants: BTreeMap<String, Vec<Degradation>>,
    /// Write a template caption per frame.
    pub captions: bool,
    /// Noisy prior poses.
    pub prior: Option<PriorNoise>,
    /// Export the scene's map into `map/`.
    pub map: Option<MapExportParams>,
    /// Seed of every random stage (noise, degradations).
    pub seed: u64,
    /// The scene tile cache used while rendering.
    pub cache: CacheParams,
}

impl FlightParams {
    /// The defaults of `skyloc sim flight`: 512 x 384, 60 deg horizontal
    /// field of view, depth, labels, a strided visible cloud, a night
    /// variant, captions, default prior noise, the map at native GSD.
    pub fn standard() -> Result<Self> {
        let mut variants = BTreeMap::new();
        variants.insert(
            "night".to_owned(),
            vec![Degradation::LowLight(LowLightParams::night())],
        );
        Ok(Self {
            camera: Intrinsics::from_fov(DEFAULT_WIDTH, DEFAULT_HEIGHT, DEFAULT_HFOV_DEG)?,
            render: RenderParams::default(),
            depth: true,
            labels: true,
            cloud: Some(CloudParams {
                stride: DEFAULT_CLOUD_STRIDE,
                ..CloudParams::default()
            }),
            lidar: None,
            variants,
            captions: true,
            prior: Some(PriorNoise::default()),
            map: Some(MapExportParams::default()),
            seed: 0,
            cache: CacheParams::default(),
        })
    }
}

/// Default image width of simulated frames, pixels.
pub const DEFAULT_WIDTH: u32 = 512;
/// Default image height, pixels.
pub const DEFAULT_HEIGHT: u32 = 384;
/// Default horizontal field of view, degrees.
pub const DEFAULT_HFOV_DEG: f64 = 60.0;
/// Default pixel stride of the visible cloud.
pub const DEFAULT_CLOUD_STRIDE: usize = 4;

/// What [`write_flight`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct FlightSummary {
    /// The manifest written to `flight.json`.
    pub flight: Flight,
    /// Frames skipped and why (`(frame, reason)`), in trajectory order.
    pub skipped: Vec<(String, String)>,
}

/// Progress callback: `(frames done, frames total)`.
pub type ProgressFn<'a> = &'a (dyn Fn(usize, usize) + Sync);

fn png_bytes(img: &Raster<u8>, path: &Path) -> Result<Vec<u8>> {
    let color = match img.bands {
        1 => image::ExtendedColorType::L8,
        3 => image::ExtendedColorType::Rgb8,
        4 => image::ExtendedColorType::Rgba8,
        b => {
            return Err(Error::Image {
                path: path.to_path_buf(),
                message: format!("cannot write a {b}-band image as PNG"),
            });
        }
    };
    let mut out = Vec::new();
    let w = u32::try_from(img.width).map_err(|_| Error::params("image too wide"))?;
    let h = u32::try_from(img.height).map_err(|_| Error::params("image too tall"))?;
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(&img.data, w, h, color)
        .map_err(|e| Error::Image {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
    Ok(out)
}

fn write_png(folder: &Path, rel: &str, img: &Raster<u8>) -> Result<()> {
    let path = folder.join(rel);
    let bytes = png_bytes(img, &path)?;
    skyloc_core::fsutil::write_bytes_atomic(&path, &bytes)?;
    Ok(())
}

fn mkdir(folder: &Path, rel: &str) -> Result<()> {
    let d = folder.join(rel);
    std::fs::create_dir_all(&d).map_err(|e| skyloc_core::Error::io(&d, e))?;
    Ok(())
}

/// Renders every frame of `trajectory` over `scene` and writes a flight
/// folder (`docs/FLIGHT_FORMAT.md`): images, depth, labels, clouds,
/// variants, captions, priors, the map and `flight.json` (written last, so
/// a folder with a `flight.json` is complete). Frames the renderer rejects
/// (camera below ground, outside the map, too little map in view) are
/// skipped and listed, never written as black images; an error if no frame
/// is left. `generator` is recorded in `flight.json` (scene and trajectory
/// parameters).
pub fn write_flight(
    scene: &dyn Scene,
    trajectory: &Trajectory,
    params: &FlightParams,
    folder: &Path,
    generator: serde_json::Value,
    progress: ProgressFn<'_>,
) -> Result<FlightSummary> {
    let info = scene.info().clone();
    let frames = &trajectory.frames;
    if frames.is_empty() {
        return Err(Error::params("the trajectory has no frames"));
    }
    // Every ground pixel is generated once: the map export and all frames
    // read the same cached tiles.
    let cached = CachedScene::new(scene, params.cache)?;
    let scene: &dyn Scene = &cached;
    mkdir(folder, IMAGES_DIR)?;
    let k = params.camera;
    let mut flight = Flight::new(info.name.clone(), info.crs.clone());
    flight
        .cameras
        .insert(SIM_CAMERA.to_owned(), FlightCamera::from_intrinsics(&k));
    if let Some(map) = &params.map {
        let files = export_map(scene, folder, map)?;
        flight.map = FlightMap {
            ortho: files.ortho,
            dsm: files.dsm,
            labels: files.labels,
            cloud: None,
            ortho_georef: None,
            label_names: if info.has_labels {
                LandCover::ALL.iter().map(|c| c.name().to_owned()).collect()
            } else {
                Vec::new()
            },
        };
    }
    let priors = params
        .prior
        .as_ref()
        .map(|noise| prior_poses(frames, noise))
        .transpose()?;
    let mut skipped: Vec<(String, String)> = trajectory.skipped.clone();
    for (i, tf) in frames.iter().enumerate() {
        progress(i, frames.len());
        let seed = params.seed.wrapping_add(i as u64);
        let out = match render(scene, &tf.pose, &k, &params.render) {
            Ok(out) => out,
            Err(Error::Frame { reason, .. }) => {
                skipped.push((tf.name.clone(), reason));
                continue;
            }
            Err(e) => return Err(e),
        };
        let name = &tf.name;
        let image = format!("{IMAGES_DIR}/{name}.png");
        write_png(folder, &image, &out.rgb)?;
        let mut frame = FlightFrame {
            name: name.clone(),
            image,
            camera: SIM_CAMERA.to_owned(),
            timestamp: tf.timestamp,
            pose: PoseRecord::from_pose(&tf.pose),
            prior: priors
                .as_ref()
                .and_then(|p| p.get(i))
                .map(PoseRecord::from_pose),
            height_above_ground: Some(tf.altitude_agl),
            depth: None,
            cloud: None,
            labels: None,
            variants: BTreeMap::new(),
            caption: None,
            sequence: None,
        };
        if params.depth {
            mkdir(folder, DEPTH_DIR)?;
            let rel = format!("{DEPTH_DIR}/{name}.tif");
            let options = geotiff::WriteOptions::default();
            geotiff::write_f32(&folder.join(&rel), &out.depth, &options)?;
            frame.depth = Some(rel);
        }
        if params.labels && info.has_labels {
            mkdir(folder, FRAME_LABELS_DIR)?;
            let rel = format!("{FRAME_LABELS_DIR}/{name}.png");
            write_png(folder, &rel, &out.labels)?;
            frame.labels = Some(rel);
        }
        if let Some(cp) = &params.cloud {
            mkdir(folder, CLOUDS_DIR)?;
            let cp = CloudParams { seed, ..*cp };
            let cloud = visible_cloud(&out, &tf.pose, &k, &cp);
            let rel = format!("{CLOUDS_DIR}/{name}.ply");
            pointcloud::write(
                &folder.join(&rel),
                &cloud,
                &pointcloud::WriteOptions::default(),
            )?;
            frame.cloud = Some(rel);
        }
        if let Some(lp) = &params.lidar {
            mkdir(folder, LIDAR_DIR)?;
            let lp = LidarParams { seed, ..lp.clone() };
            let cloud = lidar_scan(scene, &tf.pose, &lp)?;
            let rel = format!("{LIDAR_DIR}/{name}.ply");
            pointcloud::write(
                &folder.join(&rel),
                &cloud,
                &pointcloud::WriteOptions::default(),
            )?;
            frame.variants.insert("lidar".to_owned(), rel);
        }
        for (kind, chain) in &params.variants {
            let dir = format!("{VARIANTS_DIR}/{kind}");
            mkdir(folder, &dir)?;
            let img = Degradation::apply_all(chain, &out.rgb, Some(&out.depth), seed)?;
            let rel = format!("{dir}/{name}.png");
            write_png(folder, &rel, &img)?;
            frame.variants.insert(kind.clone(), rel);
        }
        if params.captions {
            let stats = ViewStats::from_labels(
                &out.labels,
                tf.altitude_agl,
                off_nadir_deg(&tf.pose),
                heading_deg(&tf.pose),
            )?;
            frame.caption = Some(caption(&stats));
        }
        flight.frames.push(frame);
    }
    progress(frames.len(), frames.len());
    if flight.frames.is_empty() {
        return Err(Error::Scene(format!(
            "every one of the {} frames was skipped; first reason: {}",
            frames.len(),
            skipped.first().map_or("none", |s| s.1.as_str())
        )));
    }
    flight.generator = serde_json::json!({
        "software": concat!("skyloc-sim ", env!("CARGO_PKG_VERSION")),
        "seed": params.seed,
        "parameters": generator,
        "skipped": skipped.iter().map(|(f, r)| serde_json::json!({"frame": f, "reason": r})).collect::<Vec<_>>(),
    });
    flight.write(folder)?;
    Ok(FlightSummary { flight, skipped })
}

/// Adds the degraded variant `name` to the flight in `folder`: every
/// frame's image through `chain` (frame `i` with the seed `seed + i`),
/// written to `variants/<name>/<frame>.png`, then `flight.json` rewritten
/// last (atomically), so an interrupted run leaves the flight as it was and
/// a rerun redoes it. An existing variant of that name is replaced. Haze
/// reads each frame's depth when the flight has one. Returns the frames
/// written. Errors on an empty chain or a name that is not a plain folder
/// name (letters, digits, `-`, `_`).
pub fn add_variant(
    folder: &Path,
    name: &str,
    chain: &[Degradation],
    seed: u64,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<usize> {
    if name.is_empty()
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(Error::params(format!(
            "variant name {name:?}: use letters, digits, '-' and '_'"
        )));
    }
    if chain.is_empty() {
        return Err(Error::params("a variant needs at least one degradation"));
    }
    // Bad parameters fail here, before anything is written.
    let probe = Raster::new(1, 1, 3, vec![128; 3])?;
    Degradation::apply_all(chain, &probe, None, seed)?;
    let mut flight = Flight::read(folder)?;
    let dir = format!("{VARIANTS_DIR}/{name}");
    mkdir(folder, &dir)?;
    let n = flight.frames.len();
    let needs_depth = chain.iter().any(|d| matches!(d, Degradation::Haze(_)));
    for (i, frame) in flight.frames.iter_mut().enumerate() {
        progress(i, n);
        let img = skyloc_io::raster::read_u8(Flight::resolve(folder, &frame.image))?;
        let depth = match (&frame.depth, needs_depth) {
            (Some(d), true) => Some(skyloc_io::raster::read_f32(Flight::resolve(folder, d))?),
            _ => None,
        };
        let out = Degradation::apply_all(chain, &img, depth.as_ref(), seed.wrapping_add(i as u64))?;
        let rel = format!("{dir}/{}.png", frame.name);
        write_png(folder, &rel, &out)?;
        frame.variants.insert(name.to_owned(), rel);
    }
    progress(n, n);
    flight.write(folder)?;
    Ok(n)
}

/// Angle between the optical axis and straight down, degrees.
pub fn off_nadir_deg(pose: &Pose) -> f64 {
    let d = pose.viewing_direction();
    (-d[2]).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Compass heading of the image's "up" direction (camera -y) projected on
/// the ground, degrees clockwise from north.
pub fn heading_deg(pose: &Pose) -> f64 {
    let up = pose.rotation.inverse().rotate([0.0, -1.0, 0.0]);
    let h = up[0].atan2(up[1]).to_degrees();
    if h < 0.0 { h + 360.0 } else { h }
}

//! The work and finish phases (see the parent module).

use super::manifest::{
    Counts, InputHash, MANIFEST_FILE, MANIFEST_FORMAT, MANIFEST_SCHEMA, MANIFEST_VERSION, Manifest,
    WARNINGS_FILE,
};
use super::{STATE_DIR, Shard, hash_file, hash_json};
use crate::error::Warning;
use crate::{Error, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use skyloc_core::fsutil::{read_text, write_bytes_atomic};
use skyloc_io::flight::{Flight, FlightFrame};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Where per-frame records live inside [`STATE_DIR`].
const FRAMES_SUBDIR: &str = "frames";
/// Where per-shard tile indices live inside [`STATE_DIR`].
const TILES_SUBDIR: &str = "tiles";
/// Output sub-folders and the merged tile index (the dataset layout).
use crate::layout::{
    DRONE_DEPTH, DRONE_IMAGES, DRONE_LIDAR, SATELLITE_DIR as SATELLITE, TILES_JSON as TILES_FILE,
};
/// Version of the per-frame record layout (part of the parameter hash).
const RECORD_VERSION: u32 = 1;
/// The parameters of the build, inside [`STATE_DIR`].
const PARAMS_FILE: &str = "params.json";

/// A flight and the folder its relative paths are relative to.
#[derive(Debug, Clone)]
pub struct BuildInput {
    /// The flight.
    pub flight: Flight,
    /// Its folder.
    pub root: PathBuf,
}

impl BuildInput {
    /// Reads `<folder>/flight.json`.
    pub fn open(folder: impl Into<PathBuf>) -> Result<Self> {
        let root = folder.into();
        let flight = Flight::read(&root)?;
        Ok(Self { flight, root })
    }

    fn path(&self, rel: &str) -> PathBuf {
        Flight::resolve(&self.root, rel)
    }
}

/// How footprints are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FootprintChoice {
    /// Exact camera rays against the DSM of the flight (the default; falls
    /// back to a plane at the ground height under the camera without DSM).
    #[default]
    Exact,
    /// Exact camera rays against the horizontal plane under the camera.
    Plane,
    /// The GTA-UAV formula from the pose's GTA angles (compatibility).
    GtaFormula,
}

/// The tile stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TileStage {
    /// Scheme and zoom levels.
    pub scheme: crate::tiles::TileScheme,
    /// Cutting parameters.
    pub params: crate::tiles::TileParams,
}

impl Default for TileStage {
    /// The GTA-UAV scheme with automatic zoom levels.
    fn default() -> Self {
        Self {
            scheme: crate::tiles::TileScheme::Gta { zooms: Vec::new() },
            params: crate::tiles::TileParams::default(),
        }
    }
}

/// Deepest automatic zoom level.
const AUTO_MAX_ZOOM: u32 = 16;
/// Automatic zoom levels keep tiles whose side is within this factor of
/// the square root of the smallest and largest nominal footprint area (a
/// tile much smaller or larger than a footprint can never reach the
/// positive IoU: IoU <= min(A, T) / max(A, T)).
const AUTO_TILE_FACTOR: f64 = 2.0;

/// The nominal footprint side `sqrt(W L)` of a frame over flat ground at
/// its height above ground (`None` without a height).
fn nominal_side(k: &skyloc_core::camera::Intrinsics, hag: f64) -> f64 {
    let w = hag * f64::from(k.width) / k.fx;
    let l = hag * f64::from(k.height) / k.fy;
    (w * l).sqrt()
}

/// The GTA scheme with `zooms: []` means "automatic": every level whose
/// tile side lies in `[s_min / 2, 2 s_max]`, with `s_min`, `s_max` the
/// smallest and largest nominal footprint side of the frames; at least the
/// level nearest to that range.
///
/// `to_world` converts map coordinates into the flight's frame when the
/// two CRSs differ (a lon/lat map), so that the map's side is in metres as
/// the footprints are.
fn resolve_scheme(
    map: &crate::tiles::MapSource,
    scheme: &crate::tiles::TileScheme,
    sides: (f64, f64),
    to_world: Option<crate::tiles::CrsTransform>,
) -> crate::tiles::TileScheme {
    use crate::tiles::TileScheme;
    match scheme {
        TileScheme::Gta { zooms } if zooms.is_empty() => {
            let side_m = match (map.geo(), to_world) {
                (Some(g), Some(t)) => {
                    // The square-padded map's side: its longer edge.
                    let (w, h) = (map.width() as f64, map.height() as f64);
                    let at = |c: f64, r: f64| t.apply(g.pixel_to_map(c, r));
                    let (tl, tr, bl) = (at(0.0, 0.0), at(w, 0.0), at(0.0, h));
                    let len = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
                    len(tl, tr).max(len(tl, bl))
                }
                (g, _) => {
                    let px = g.map_or(1.0, |g| g.pixel_size()[0]);
                    map.width().max(map.height()) as f64 * px
                }
            };
            let (lo, hi) = (sides.0 / AUTO_TILE_FACTOR, sides.1 * AUTO_TILE_FACTOR);
            let tile = |z: u32| side_m / f64::from(1u32 << z);
            let mut zooms: Vec<u32> = (0..=AUTO_MAX_ZOOM)
                .filter(|&z| (lo..=hi).contains(&tile(z)))
                .collect();
            if zooms.is_empty() {
                let target = (lo * hi).sqrt();
                let z = (0..=AUTO_MAX_ZOOM)
                    .min_by(|&a, &b| {
                        (tile(a) / target)
                            .ln()
                            .abs()
                            .total_cmp(&(tile(b) / target).ln().abs())
                    })
                    .unwrap_or(0);
                zooms.push(z);
            }
            TileScheme::Gta { zooms }
        }
        other => other.clone(),
    }
}

/// The point-cloud stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CloudStage {
    /// Frustum crop.
    pub crop: crate::cloud::CropParams,
    /// Sampling to a fixed count.
    pub sample: crate::cloud::SampleParams,
    /// Centre and scale to the unit sphere.
    pub normalize: bool,
}

/// The depth-map stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepthStage {
    /// Splat parameters.
    pub params: crate::depth::SplatParams,
}

/// How to split.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SplitChoice {
    /// Seed of the same-area shuffle (first 4/5 train).
    pub seed: u64,
    /// Cross-area rule (`None`: no cross-area files).
    pub cross: Option<CrossRule>,
}

impl Default for SplitChoice {
    fn default() -> Self {
        Self {
            seed: DEFAULT_SPLIT_SEED,
            cross: Some(CrossRule::MapCentre),
        }
    }
}

/// Default seed of the same-area split.
pub const DEFAULT_SPLIT_SEED: u64 = 0;

/// Cross-area split rules, in the loc frame of the pair files.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CrossRule {
    /// Train west of the vertical line through the map's centre.
    MapCentre,
    /// Train where loc x < `x` (GTA-UAV: 3375).
    VerticalLine {
        /// The line.
        x: f64,
    },
    /// Train where `normal . loc < offset`.
    HalfPlane {
        /// Line normal.
        normal: [f64; 2],
        /// Offset.
        offset: f64,
    },
    /// Train inside the polygon (loc frame).
    Polygon {
        /// Vertices.
        vertices: Vec<[f64; 2]>,
    },
    /// By region name (image name up to the first `_`).
    Regions {
        /// Train regions.
        train: Vec<String>,
        /// Test regions.
        test: Vec<String>,
    },
}

impl SplitChoice {
    /// The split rules to apply: same-area, then cross-area when asked.
    pub fn rules(&self, index: &crate::tiles::TileIndex) -> Result<Vec<crate::splits::SplitRule>> {
        use crate::splits::SplitRule;
        let mut rules = vec![SplitRule::SameArea { seed: self.seed }];
        if let Some(cross) = &self.cross {
            rules.push(match cross {
                CrossRule::MapCentre => {
                    let [w, h] = index.map_size_px;
                    let centre = index.geo.pixel_to_map(w as f64 / 2.0, h as f64 / 2.0);
                    SplitRule::VerticalLine {
                        x: index.loc_from_map(centre)[0],
                    }
                }
                CrossRule::VerticalLine { x } => SplitRule::VerticalLine { x: *x },
                CrossRule::HalfPlane { normal, offset } => SplitRule::HalfPlane {
                    normal: *normal,
                    offset: *offset,
                },
                CrossRule::Polygon { vertices } => {
                    SplitRule::Polygon(skyloc_core::polygon::Polygon::new(vertices.clone()))
                }
                CrossRule::Regions { train, test } => SplitRule::Regions {
                    train: train.clone(),
                    test: test.clone(),
                },
            });
        }
        Ok(rules)
    }
}

/// Every parameter of a build (recorded in the manifest; its hash decides
/// which frames a resumed build can reuse).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BuildParams {
    /// Satellite tiles.
    pub tiles: TileStage,
    /// Footprints.
    pub footprint: FootprintChoice,
    /// Pairing thresholds and candidates.
    pub pairing: crate::pairing::PairParams,
    /// Point clouds (when the flight has a map cloud or per-frame clouds).
    pub cloud: Option<CloudStage>,
    /// Depth maps (needs the cloud stage).
    pub depth: Option<DepthStage>,
    /// Splits.
    pub split: SplitChoice,
}

/// Progress of a long stage, for progress bars.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress<'a> {
    /// The stage (`"tiles"`, `"frames"`, `"pairs"`).
    pub stage: &'a str,
    /// Items done.
    pub done: usize,
    /// Items in the stage.
    pub total: usize,
}

/// What one processed frame left behind (`.skyloc/frames/<name>.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FrameRecord {
    /// Frame name.
    pub name: String,
    /// Index in the flight.
    pub index: usize,
    /// Hash of the parameters and the frame's inputs.
    pub hash: String,
    /// Image file name under `drone/images`.
    pub image: String,
    /// blake3 of the input image.
    pub image_blake3: String,
    /// Footprint polygon, map frame.
    pub footprint: Vec<[f64; 2]>,
    /// Camera centre, map frame.
    pub camera: [f64; 3],
    /// GTA-UAV-style metadata.
    pub metadata: crate::gta::DroneMetadata,
    /// Cloud file name under `drone/lidar`, when written.
    pub lidar: Option<String>,
    /// Depth file name under `drone/depth`, when written.
    pub depth: Option<String>,
    /// Caption.
    pub caption: String,
    /// Warnings raised while processing (the frame may still be usable).
    pub warnings: Vec<Warning>,
}

/// The result of a build or finish.
#[derive(Debug, Clone, PartialEq)]
pub struct BuildReport {
    /// The manifest (`None` after a shard's work phase only).
    pub manifest: Option<Manifest>,
    /// Counts of the phase that ran.
    pub counts: Counts,
    /// Warnings of the phase that ran.
    pub warnings: Vec<Warning>,
    /// Frames reused from an earlier run (resume; not in the manifest, so
    /// that a resumed build writes the same bytes as a fresh one).
    pub frames_reused: usize,
}

/// The state a frame leaves in `.skyloc/frames/<name>.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "state", rename_all = "snake_case")]
enum FrameState {
    /// Processed.
    Done(FrameRecord),
    /// Skipped, with the reason.
    Skipped(SkippedFrame),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct SkippedFrame {
    name: String,
    index: usize,
    hash: String,
    warning: Warning,
}

/// The shared, read-only inputs of the work phase.
struct Context<'a> {
    input: &'a BuildInput,
    out: &'a Path,
    params: &'a BuildParams,
    params_hash: String,
    dsm: Option<DsmMosaic>,
    map_cloud: Option<skyloc_core::pointcloud::PointCloud>,
}

/// Several DSM rasters answering as one elevation model (first hit wins,
/// in the order of `map.dsm`).
struct DsmMosaic(Vec<skyloc_io::raster::Dsm>);

impl skyloc_core::elevation::ElevationModel for DsmMosaic {
    fn height_at(&self, x: f64, y: f64) -> Option<f64> {
        self.0.iter().find_map(|d| d.height_at(x, y))
    }
    fn height_range(&self) -> (f64, f64) {
        self.0
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |acc, d| {
                let (lo, hi) = d.height_range();
                (acc.0.min(lo), acc.1.max(hi))
            })
    }
    fn resolution(&self) -> f64 {
        self.0
            .iter()
            .map(|d| d.resolution())
            .fold(f64::INFINITY, f64::min)
    }
}

fn state_path(out: &Path, name: &str) -> PathBuf {
    out.join(STATE_DIR)
        .join(FRAMES_SUBDIR)
        .join(format!("{name}.json"))
}

/// The folder of the shards' tile parts.
fn tiles_state_dir(out: &Path) -> PathBuf {
    out.join(STATE_DIR).join(TILES_SUBDIR)
}

/// The tile index that shard `index` of `count` cut.
fn tile_part_path(out: &Path, index: usize, count: usize) -> PathBuf {
    tiles_state_dir(out).join(format!("{index}-of-{count}.json"))
}

/// The shard layouts (`n` of `i-of-n.json`) whose tile parts are in the
/// state folder, and the part files, sorted.
fn tile_parts(out: &Path) -> Result<BTreeMap<usize, Vec<(usize, PathBuf)>>> {
    let dir = tiles_state_dir(out);
    let mut layouts: BTreeMap<usize, Vec<(usize, PathBuf)>> = BTreeMap::new();
    let entries = match std::fs::read_dir(&dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(layouts),
        Err(e) => return Err(skyloc_core::Error::io(&dir, e).into()),
    };
    for entry in entries {
        let path = entry.map_err(|e| skyloc_core::Error::io(&dir, e))?.path();
        let Some(stem) = path
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_suffix(".json"))
        else {
            continue;
        };
        let Some((i, n)) = stem.split_once("-of-") else {
            continue;
        };
        if let (Ok(i), Ok(n)) = (i.parse::<usize>(), n.parse::<usize>()) {
            layouts.entry(n).or_default().push((i, path));
        }
    }
    for parts in layouts.values_mut() {
        parts.sort();
    }
    Ok(layouts)
}

/// Removes tile parts of an earlier build of this folder with another
/// number of shards (their tiles are cut again by this layout).
fn remove_stale_tile_parts(out: &Path, count: usize) -> Result<()> {
    for (n, parts) in tile_parts(out)? {
        if n != count {
            for (_, path) in parts {
                match std::fs::remove_file(&path) {
                    Ok(()) => {}
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                    Err(e) => return Err(skyloc_core::Error::io(&path, e).into()),
                }
            }
        }
    }
    Ok(())
}

/// The tile index of the whole build: the parts every shard left, merged.
fn merged_tile_index(out: &Path) -> Result<crate::tiles::TileIndex> {
    let dir = tiles_state_dir(out);
    let layouts = tile_parts(out)?;
    let (count, parts) = match layouts.len() {
        0 => {
            return Err(Error::input(
                &dir,
                "no tile index: no shard of the build has cut its tiles",
            ));
        }
        1 => layouts.into_iter().next().unwrap_or_default(),
        _ => {
            return Err(Error::input(
                &dir,
                format!(
                    "tile parts of builds with {:?} shards are mixed; rebuild with one shard count",
                    layouts.keys().collect::<Vec<_>>()
                ),
            ));
        }
    };
    let have: std::collections::BTreeSet<usize> = parts.iter().map(|(i, _)| *i).collect();
    if let Some(missing) = (0..count).find(|i| !have.contains(i)) {
        return Err(Error::input(
            &dir,
            format!("no tiles of shard {missing}/{count}: that shard has not run"),
        ));
    }
    let indices = parts
        .iter()
        .filter(|(i, _)| *i < count)
        .map(|(_, p)| crate::tiles::TileIndex::read_json(p))
        .collect::<Result<Vec<_>>>()?;
    crate::tiles::TileIndex::merge(indices)
}

fn mkdirs(out: &Path, rels: &[&str]) -> Result<()> {
    for rel in rels {
        let d = out.join(rel);
        std::fs::create_dir_all(&d).map_err(|e| skyloc_core::Error::io(&d, e))?;
    }
    Ok(())
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let mut text = serde_json::to_string_pretty(value)
        .map_err(|e| Error::params(format!("cannot serialise {}: {e}", path.display())))?;
    text.push('\n');
    write_bytes_atomic(path, text.as_bytes())?;
    Ok(())
}

fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let text = read_text(path)?;
    serde_json::from_str(&text).map_err(|e| {
        Error::Core(skyloc_core::Error::parse(
            path,
            skyloc_core::Location::Line(e.line() as u64),
            e.to_string(),
        ))
    })
}

/// Whether two CRSs are known to differ (EPSG codes, else WKT text; see
/// [`skyloc_core::crs::Crs::same_as`]); undeclared or undecidable: no.
fn crs_differ(a: Option<&skyloc_core::crs::Crs>, b: Option<&skyloc_core::crs::Crs>) -> bool {
    match (a, b) {
        (Some(x), Some(y)) => x.same_as(y) == Some(false),
        _ => false,
    }
}

/// The conversion of positions from CRS `from` into CRS `to` (e.g. world
/// positions into a lon/lat map's), when the two differ and both convert
/// to lon/lat.
fn crs_transform(
    from: Option<&skyloc_core::crs::Crs>,
    to: Option<&skyloc_core::crs::Crs>,
) -> Option<crate::tiles::CrsTransform> {
    match (from, to) {
        (Some(f), Some(t)) if crs_differ(Some(f), Some(t)) => crate::tiles::CrsTransform::new(f, t),
        _ => None,
    }
}

/// Opens the ortho mosaic of the flight.
fn open_map(input: &BuildInput) -> Result<(crate::tiles::MapSource, Vec<PathBuf>)> {
    let manifest = input.root.join(skyloc_io::flight::FLIGHT_FILE);
    if input.flight.map.ortho.is_empty() {
        return Err(Error::input(
            manifest,
            "the flight has no ortho map (map.ortho is empty); satellite tiles need one",
        ));
    }
    let paths: Vec<PathBuf> = input
        .flight
        .map
        .ortho
        .iter()
        .map(|r| input.path(r))
        .collect();
    let mut rasters = paths
        .iter()
        .map(skyloc_io::raster::read_u8)
        .collect::<std::result::Result<Vec<_>, _>>()?;
    if let (Some(g), [r]) = (&input.flight.map.ortho_georef, rasters.as_mut_slice()) {
        r.geo = Some(g.geotransform);
        r.crs = Some(g.crs.clone());
    }
    let map = crate::tiles::MapSource::from_rasters(rasters)?;
    if crs_differ(map.crs(), input.flight.crs.as_ref())
        && crs_transform(input.flight.crs.as_ref(), map.crs()).is_none()
    {
        return Err(Error::input(
            manifest,
            format!(
                "the ortho's CRS {} differs from the flight's {}, and one of them does not convert to lon/lat (WGS 84 UTM or EPSG:4326)",
                skyloc_core::crs::label(map.crs()),
                skyloc_core::crs::label(input.flight.crs.as_ref())
            ),
        ));
    }
    Ok((map, paths))
}

/// The work phase for one shard: this shard's tiles and frames.
pub fn work(
    input: &BuildInput,
    out: &Path,
    params: &BuildParams,
    shard: Shard,
    progress: &(dyn Fn(Progress<'_>) + Sync),
) -> Result<BuildReport> {
    let manifest_path = input.root.join(skyloc_io::flight::FLIGHT_FILE);
    if input.flight.frames.is_empty() {
        return Err(Error::input(manifest_path, "the flight has no frames"));
    }
    params.pairing.validate()?;
    mkdirs(
        out,
        &[
            DRONE_IMAGES,
            SATELLITE,
            &format!("{STATE_DIR}/{FRAMES_SUBDIR}"),
            &format!("{STATE_DIR}/{TILES_SUBDIR}"),
        ],
    )?;
    let params_file = out.join(STATE_DIR).join(PARAMS_FILE);
    if let Ok(old) = read_json::<BuildParams>(&params_file)
        && &old != params
        && shard.count > 1
    {
        return Err(Error::input(
            &params_file,
            "another shard of this output folder used different parameters",
        ));
    }
    write_json(&params_file, params)?;
    let (map, _) = open_map(input)?;
    let mut counts = Counts {
        frames_in: input.flight.frames.len(),
        ..Counts::default()
    };

    let dsm = if input.flight.map.dsm.is_empty() {
        None
    } else {
        let tiles = input
            .flight
            .map
            .dsm
            .iter()
            .map(|r| skyloc_io::raster::Dsm::open(input.path(r)))
            .collect::<std::result::Result<Vec<_>, _>>()?;
        // Footprints intersect rays in the flight's frame with the DSM:
        // a DSM in another CRS would give silently wrong ground.
        for (rel, d) in input.flight.map.dsm.iter().zip(&tiles) {
            let crs = d.raster().crs.as_ref();
            if crs_differ(crs, input.flight.crs.as_ref()) {
                return Err(Error::input(
                    input.path(rel),
                    format!(
                        "the DSM's CRS {} differs from the flight's {}",
                        crs.map_or_else(|| "-".to_owned(), ToString::to_string),
                        input
                            .flight
                            .crs
                            .as_ref()
                            .map_or_else(|| "-".to_owned(), ToString::to_string)
                    ),
                ));
            }
        }
        Some(DsmMosaic(tiles))
    };
    let sides = input
        .flight
        .frames
        .iter()
        .filter_map(|f| {
            let k = input.flight.intrinsics(f).ok()?;
            let c = f.pose().ok()?.camera_center();
            let hag = f.height_above_ground.or_else(|| {
                let d = dsm.as_ref()?;
                Some(c[2] - skyloc_core::elevation::ElevationModel::height_at(d, c[0], c[1])?)
            })?;
            (hag > 0.0).then(|| nominal_side(&k, hag))
        })
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), s| {
            (lo.min(s), hi.max(s))
        });
    if !sides.0.is_finite() {
        return Err(Error::input(
            manifest_path,
            "no frame has a usable pose, camera and height above ground",
        ));
    }
    // Tiles: every shard cuts its part (tile j of the scheme's order goes
    // to shard j % n) and leaves that part's index for the merge.
    {
        progress(Progress {
            stage: "tiles",
            done: 0,
            total: 1,
        });
        let to_world = crs_transform(map.crs(), input.flight.crs.as_ref());
        let scheme = resolve_scheme(&map, &params.tiles.scheme, sides, to_world);
        let part = crate::tiles::TilePart {
            index: shard.index,
            count: shard.count,
        };
        let index = crate::tiles::cut_tiles_part(
            &map,
            &scheme,
            &params.tiles.params,
            &out.join(SATELLITE),
            part,
        )?;
        for t in &index.tiles {
            *counts.tiles_per_zoom.entry(t.zoom).or_insert(0) += 1;
        }
        counts.tiles_skipped = index.filtered.len();
        remove_stale_tile_parts(out, shard.count)?;
        index.write_json(&tile_part_path(out, shard.index, shard.count))?;
        progress(Progress {
            stage: "tiles",
            done: 1,
            total: 1,
        });
    }
    drop(map);
    let map_cloud = match (&params.cloud, &input.flight.map.cloud) {
        (Some(_), Some(rel)) => {
            let path = input.path(rel);
            let cloud = skyloc_io::pointcloud::read(&path)?;
            if crs_differ(cloud.crs.as_ref(), input.flight.crs.as_ref()) {
                return Err(Error::input(
                    path,
                    format!(
                        "the cloud's CRS {} differs from the flight's {}",
                        skyloc_core::crs::label(cloud.crs.as_ref()),
                        skyloc_core::crs::label(input.flight.crs.as_ref())
                    ),
                ));
            }
            Some(cloud)
        }
        _ => None,
    };
    if params.cloud.is_some() {
        mkdirs(out, &[DRONE_LIDAR])?;
    }
    if params.depth.is_some() {
        mkdirs(out, &[DRONE_DEPTH])?;
    }
    let ctx = Context {
        input,
        out,
        params,
        params_hash: hash_json(&(RECORD_VERSION, params))?,
        dsm,
        map_cloud,
    };
    let mine: Vec<usize> = (0..input.flight.frames.len())
        .filter(|&i| shard.owns(i))
        .collect();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let states: Vec<(FrameState, bool)> = mine
        .par_iter()
        .map(|&i| {
            let r = process_frame(&ctx, i);
            let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            progress(Progress {
                stage: "frames",
                done: n,
                total: mine.len(),
            });
            r
        })
        .collect::<Result<Vec<_>>>()?;
    let mut warnings = Vec::new();
    let mut frames_reused = 0;
    for (state, reused) in &states {
        match state {
            FrameState::Done(r) => {
                frames_reused += usize::from(*reused);
                counts.clouds += usize::from(r.lidar.is_some());
                counts.depth_maps += usize::from(r.depth.is_some());
                warnings.extend(r.warnings.iter().cloned());
            }
            FrameState::Skipped(s) => {
                counts.frames_skipped += 1;
                warnings.push(s.warning.clone());
            }
        }
    }
    warnings.sort();
    Ok(BuildReport {
        manifest: None,
        counts,
        warnings,
        frames_reused,
    })
}

fn skipped(i: usize, name: &str, hash: &str, stage: &str, message: String) -> FrameState {
    FrameState::Skipped(SkippedFrame {
        name: name.to_owned(),
        index: i,
        hash: hash.to_owned(),
        warning: Warning {
            frame: name.to_owned(),
            stage: stage.to_owned(),
            message,
        },
    })
}

/// Processes frame `i`; returns its state and whether it was reused from
/// an earlier run. Per-frame problems become a skipped state; only output
/// failures are errors.
fn process_frame(ctx: &Context<'_>, i: usize) -> Result<(FrameState, bool)> {
    let flight = &ctx.input.flight;
    let Some(frame) = flight.frames.get(i) else {
        return Err(Error::params(format!("no frame {i}")));
    };
    let name = frame.name.as_str();
    let hash = hash_json(&(&ctx.params_hash, frame, flight.cameras.get(&frame.camera)))?;
    let state_file = state_path(ctx.out, name);
    if let Ok(FrameState::Done(old)) = read_json::<FrameState>(&state_file)
        && old.hash == hash
        && outputs_exist(ctx.out, &old)
    {
        return Ok((FrameState::Done(old), true));
    }
    let state = match frame_outputs(ctx, i, frame, &hash) {
        Ok(state) => state,
        // Writing failed: not the frame's fault, so the build stops.
        Err(("output", message)) => {
            return Err(Error::input(ctx.out, format!("frame {name:?}: {message}")));
        }
        Err((stage, message)) => skipped(i, name, &hash, stage, message),
    };
    write_json(&state_file, &state)?;
    Ok((state, false))
}

fn outputs_exist(out: &Path, r: &FrameRecord) -> bool {
    out.join(DRONE_IMAGES).join(&r.image).is_file()
        && r.lidar
            .as_ref()
            .is_none_or(|f| out.join(DRONE_LIDAR).join(f).is_file())
        && r.depth
            .as_ref()
            .is_none_or(|f| out.join(DRONE_DEPTH).join(f).is_file())
}

type FrameFailure = (&'static str, String);

fn frame_outputs(
    ctx: &Context<'_>,
    i: usize,
    frame: &FlightFrame,
    hash: &str,
) -> std::result::Result<FrameState, FrameFailure> {
    let flight = &ctx.input.flight;
    let params = ctx.params;
    let name = frame.name.as_str();
    let pose = frame.pose().map_err(|e| ("input", format!("pose: {e}")))?;
    let k = flight
        .intrinsics(frame)
        .map_err(|e| ("input", format!("camera: {e}")))?;
    let image_path = ctx.input.path(&frame.image);
    let bytes =
        skyloc_core::fsutil::read_file(&image_path).map_err(|e| ("input", e.to_string()))?;
    let dims = image::ImageReader::new(std::io::Cursor::new(&bytes))
        .with_guessed_format()
        .map_err(|e| ("input", format!("{}: {e}", image_path.display())))?
        .into_dimensions()
        .map_err(|e| {
            (
                "input",
                format!("{}: not a readable image: {e}", image_path.display()),
            )
        })?;
    if dims != (k.width, k.height) {
        return Err((
            "input",
            format!(
                "{}: image is {} x {} but camera {:?} is {} x {}",
                image_path.display(),
                dims.0,
                dims.1,
                frame.camera,
                k.width,
                k.height
            ),
        ));
    }
    let center = pose.camera_center();
    let ground_under = ctx
        .dsm
        .as_ref()
        .and_then(|d| skyloc_core::elevation::ElevationModel::height_at(d, center[0], center[1]));
    let hag = frame
        .height_above_ground
        .or(ground_under.map(|g| center[2] - g))
        .ok_or((
            "footprint",
            "no height above ground and no DSM under the camera".to_owned(),
        ))?;
    if !(hag > 0.0) {
        return Err((
            "footprint",
            format!("camera {hag:.2} m above ground (below or on it)"),
        ));
    }
    let angles =
        skyloc_core::pose::EulerConvention::from_pose(skyloc_core::pose::EulerKind::GtaUav, &pose)
            .angles();
    let mut warnings = Vec::new();
    let plane = crate::footprint::GroundModel::Plane(center[2] - hag);
    let footprint = match params.footprint {
        FootprintChoice::Exact => match &ctx.dsm {
            Some(dsm) => crate::footprint::exact_footprint(
                &pose,
                &k,
                crate::footprint::GroundModel::Elevation(dsm),
            )
            .or_else(|e| {
                // The DSM does not cover the whole view (a corner ray
                // leaves it): the plane at the ground under the camera.
                warnings.push(Warning {
                    frame: name.to_owned(),
                    stage: "footprint".to_owned(),
                    message: format!(
                        "{e}; used the plane z = {:.2} m under the camera",
                        center[2] - hag
                    ),
                });
                crate::footprint::exact_footprint(&pose, &k, plane)
            }),
            None => crate::footprint::exact_footprint(&pose, &k, plane),
        },
        FootprintChoice::Plane => crate::footprint::exact_footprint(&pose, &k, plane),
        FootprintChoice::GtaFormula => {
            crate::footprint::gta_footprint(&crate::footprint::GtaFootprintInput {
                height: hag,
                rot_x: angles[0],
                rot_y: angles[1],
                rot_z: angles[2],
                cx: center[0],
                cy: center[1],
                hfov_deg: k.hfov_deg(),
                vfov_deg: k.vfov_deg(),
            })
        }
    }
    .map_err(|e| ("footprint", e.to_string()))?;

    let ext = match skyloc_core::fsutil::extension_lower(&image_path) {
        e if e.is_empty() => "png".to_owned(),
        e => e,
    };
    let image_name = format!("{name}.{ext}");
    write_bytes_atomic(&ctx.out.join(DRONE_IMAGES).join(&image_name), &bytes)
        .map_err(|e| ("output", e.to_string()))?;
    let mut lidar = None;
    let mut depth = None;
    if let Some(stage) = &params.cloud {
        let source = match &frame.cloud {
            Some(rel) => Some(
                skyloc_io::pointcloud::read(&ctx.input.path(rel))
                    .map_err(|e| ("cloud", e.to_string()))?,
            ),
            None => None,
        };
        if let Some(cloud) = source.as_ref().or(ctx.map_cloud.as_ref()) {
            let cropped = crate::cloud::frustum_crop(cloud, &pose, &k, &stage.crop)
                .map_err(|e| ("cloud", e.to_string()))?;
            if cropped.is_empty() {
                warnings.push(Warning {
                    frame: name.to_owned(),
                    stage: "cloud".to_owned(),
                    message: "no point of the cloud inside the frustum".to_owned(),
                });
            } else {
                if let Some(ds) = &params.depth {
                    let map = crate::depth::splat(&cropped.positions, &ds.params)
                        .map_err(|e| ("depth", e.to_string()))?;
                    let file = format!("{name}.png");
                    crate::depth::write_depth_png(&ctx.out.join(DRONE_DEPTH).join(&file), &map)
                        .map_err(|e| ("output", e.to_string()))?;
                    depth = Some(file);
                }
                let mut sampled = crate::cloud::sample(&cropped, &stage.sample)
                    .map_err(|e| ("cloud", e.to_string()))?;
                if stage.normalize {
                    crate::cloud::normalize_unit_sphere(&mut sampled);
                }
                let file = format!("{name}.ply");
                skyloc_io::pointcloud::write(
                    &ctx.out.join(DRONE_LIDAR).join(&file),
                    &sampled,
                    &skyloc_io::pointcloud::WriteOptions::default(),
                )
                .map_err(|e| ("output", e.to_string()))?;
                lidar = Some(file);
            }
        }
    }
    Ok(FrameState::Done(FrameRecord {
        name: name.to_owned(),
        index: i,
        hash: hash.to_owned(),
        image: image_name,
        image_blake3: blake3::hash(&bytes).to_hex().to_string(),
        footprint: footprint.vertices.clone(),
        camera: center,
        metadata: crate::gta::DroneMetadata {
            height: hag,
            drone_roll: 0.0,
            drone_pitch: 0.0,
            drone_yaw: angles[2],
            cam_roll: angles[0],
            cam_pitch: angles[1],
            cam_yaw: angles[2],
        },
        lidar,
        depth,
        caption: frame.caption.clone().unwrap_or_default(),
        warnings,
    }))
}

/// Work and finish in one go (an unsharded build).
pub fn build(
    input: &BuildInput,
    out: &Path,
    params: &BuildParams,
    progress: &(dyn Fn(Progress<'_>) + Sync),
) -> Result<BuildReport> {
    let worked = work(input, out, params, Shard::ALL, progress)?;
    let mut report = finish(input, out, progress)?;
    report.frames_reused = worked.frames_reused;
    Ok(report)
}

/// The finish phase: pairs, splits, tile index, warnings and manifest
/// from the state every shard left (with the parameters the shards
/// recorded). Errors when a frame has no state (a shard did not run), when
/// no frame could be paired, or when a split is empty.
pub fn finish(
    input: &BuildInput,
    out: &Path,
    progress: &(dyn Fn(Progress<'_>) + Sync),
) -> Result<BuildReport> {
    let flight = &input.flight;
    let params_file = out.join(STATE_DIR).join(PARAMS_FILE);
    if !params_file.is_file() {
        return Err(Error::input(
            out,
            "not a dataset being built: no .skyloc/params.json (run `skyloc dataset build` first)",
        ));
    }
    let params: BuildParams = read_json(&params_file)?;
    let params = &params;
    let index = merged_tile_index(out)?;
    let mut counts = Counts {
        frames_in: flight.frames.len(),
        ..Counts::default()
    };
    for t in &index.tiles {
        *counts.tiles_per_zoom.entry(t.zoom).or_insert(0) += 1;
    }
    counts.tiles_skipped = index.filtered.len();
    if index.tiles.is_empty() {
        return Err(Error::input(
            out,
            "no satellite tile was written (the map is empty or every tile was filtered)",
        ));
    }
    // Footprints are in the flight's CRS, tiles in the map's: where the two
    // differ (a UAV-VisLoc lon/lat map under a UTM flight), footprints are
    // converted into the map's CRS, where the tiles' squares are (IoU in
    // map coordinates = IoU in map pixels, as the reference computes it).
    let to_map = crs_transform(flight.crs.as_ref(), index.crs.as_ref());
    if to_map.is_none() && crs_differ(flight.crs.as_ref(), index.crs.as_ref()) {
        return Err(Error::input(
            tiles_state_dir(out),
            format!(
                "the tiles' CRS {} differs from the flight's {} and does not convert",
                skyloc_core::crs::label(index.crs.as_ref()),
                skyloc_core::crs::label(flight.crs.as_ref())
            ),
        ));
    }
    let in_map = |p: [f64; 2]| to_map.map_or(p, |t| t.apply(p));
    let visloc_json = matches!(index.scheme, crate::tiles::TileScheme::VisLoc { .. });
    let map_origin = index.geo.pixel_to_map(0.0, 0.0);
    if visloc_json
        && index
            .crs
            .as_ref()
            .and_then(|c| crate::tiles::lon_lat_of(c, map_origin))
            .is_none()
    {
        return Err(Error::input(
            out,
            format!(
                "UAV-VisLoc pair files hold lat/lon, but the map's CRS {} does not convert to lon/lat",
                skyloc_core::crs::label(index.crs.as_ref())
            ),
        ));
    }
    let mut warnings = Vec::new();
    let mut records = Vec::new();
    let mut inputs = Vec::new();
    let total = flight.frames.len();
    for (i, frame) in flight.frames.iter().enumerate() {
        let path = state_path(out, &frame.name);
        if !path.is_file() {
            return Err(Error::input(
                out,
                format!(
                    "frame {:?} (number {i}) has no state: its shard has not run",
                    frame.name
                ),
            ));
        }
        match read_json::<FrameState>(&path)? {
            FrameState::Skipped(s) => {
                counts.frames_skipped += 1;
                warnings.push(s.warning);
            }
            FrameState::Done(r) => {
                counts.clouds += usize::from(r.lidar.is_some());
                counts.depth_maps += usize::from(r.depth.is_some());
                warnings.extend(r.warnings.iter().cloned());
                inputs.push(InputHash {
                    path: frame.image.clone(),
                    blake3: r.image_blake3.clone(),
                });
                let poly = skyloc_core::polygon::Polygon::new(
                    r.footprint.iter().map(|&v| in_map(v)).collect(),
                );
                let pairs = crate::pairing::pair_frame(
                    &poly,
                    in_map([r.camera[0], r.camera[1]]),
                    &index,
                    &params.pairing,
                )?;
                if pairs.is_dropped() {
                    counts.frames_skipped += 1;
                    warnings.push(Warning {
                        frame: r.name.clone(),
                        stage: "pairing".to_owned(),
                        message: format!(
                            "no tile with IoU above {} (footprint outside the map or too small)",
                            params.pairing.semi_iou
                        ),
                    });
                    continue;
                }
                counts.frames_paired += 1;
                counts.queries += usize::from(pairs.is_query());
                counts.positive_pairs += pairs.positives.len();
                counts.semipositive_pairs += pairs.semipositives.len();
                let Some(mean) = poly.vertex_mean() else {
                    continue;
                };
                let mut rec = crate::gta::PairRecord {
                    drone_img_dir: DRONE_IMAGES.to_owned(),
                    drone_img_name: r.image.clone(),
                    drone_loc_x_y: index.loc_from_map(mean),
                    sate_img_dir: SATELLITE.to_owned(),
                    pair_pos_sate_img_list: Vec::new(),
                    pair_pos_sate_weight_list: Vec::new(),
                    pair_pos_sate_loc_x_y_list: Vec::new(),
                    pair_pos_semipos_sate_img_list: Vec::new(),
                    pair_pos_semipos_sate_weight_list: Vec::new(),
                    pair_pos_semipos_sate_loc_x_y_list: Vec::new(),
                    drone_metadata: Some(r.metadata),
                    drone_lidar_dir: r.lidar.as_ref().map(|_| DRONE_LIDAR.to_owned()),
                    drone_lidar_name: r.lidar.clone(),
                    drone_depth_dir: r.depth.as_ref().map(|_| DRONE_DEPTH.to_owned()),
                    drone_depth_name: r.depth.clone(),
                    drone_img_desc: Some(r.caption.clone()),
                    extra: BTreeMap::new(),
                };
                rec.set_pairs(&pairs, &index);
                records.push(rec);
            }
        }
        progress(Progress {
            stage: "pairs",
            done: i + 1,
            total,
        });
    }
    if records.is_empty() {
        return Err(Error::input(
            out,
            format!(
                "no frame could be paired with a tile ({} frames, {} skipped; see the warnings)",
                total, counts.frames_skipped
            ),
        ));
    }
    let tile_centres: std::collections::HashMap<&str, [f64; 2]> = index
        .tiles
        .iter()
        .filter_map(|t| Some((t.name.as_str(), t.center_lon_lat?)))
        .collect();
    let mut outputs = Vec::new();
    for rule in params.split.rules(&index)? {
        let split = crate::splits::split_records(&records, &rule)?;
        for (part, list) in [("train", &split.train), ("test", &split.test)] {
            let file = format!("{}-area-drone2sate-{part}.json", rule.prefix());
            if list.is_empty() {
                return Err(Error::input(
                    out,
                    format!(
                        "the split {file} would be empty ({} records)",
                        records.len()
                    ),
                ));
            }
            let chosen: Vec<crate::gta::PairRecord> = list
                .iter()
                .filter_map(|&j| records.get(j).cloned())
                .collect();
            if visloc_json {
                let lat_lon = chosen
                    .iter()
                    .map(|r| visloc_record(r, &index, &tile_centres))
                    .collect::<Result<Vec<_>>>()?;
                crate::gta::write_visloc_pairs(&out.join(&file), &lat_lon)?;
            } else {
                crate::gta::write_pairs(&out.join(&file), &chosen)?;
            }
            counts.splits.insert(file.clone(), chosen.len());
            outputs.push(file);
        }
    }
    index.write_json(&out.join(TILES_FILE))?;
    outputs.push(TILES_FILE.to_owned());
    warnings.sort();
    write_json(&out.join(WARNINGS_FILE), &warnings)?;
    outputs.push(WARNINGS_FILE.to_owned());
    for rel in flight
        .map
        .ortho
        .iter()
        .chain(&flight.map.dsm)
        .chain(&flight.map.cloud)
    {
        inputs.push(InputHash {
            path: rel.clone(),
            blake3: hash_file(&input.path(rel))?,
        });
    }
    inputs.sort();
    let manifest = Manifest {
        format: MANIFEST_FORMAT.to_owned(),
        version: MANIFEST_VERSION,
        schema: MANIFEST_SCHEMA.to_owned(),
        software: concat!("skyloc-dataset ", env!("CARGO_PKG_VERSION")).to_owned(),
        parameters: serde_json::to_value(params)
            .map_err(|e| Error::params(format!("cannot serialise parameters: {e}")))?,
        parameter_hash: hash_json(params)?,
        inputs,
        outputs,
        counts: counts.clone(),
        warnings: warnings.clone(),
    };
    write_json(&out.join(MANIFEST_FILE), &manifest)?;
    Ok(BuildReport {
        manifest: Some(manifest),
        counts,
        warnings,
        frames_reused: 0,
    })
}

/// `[lat, lon]` of loc-frame position `loc` (the reference's order).
fn lat_lon_of_loc(index: &crate::tiles::TileIndex, loc: [f64; 2]) -> Option<[f64; 2]> {
    let map = index.loc.map_from_loc(loc);
    let [lon, lat] = crate::tiles::lon_lat_of(index.crs.as_ref()?, map)?;
    Some([lat, lon])
}

/// The UAV-VisLoc form of a pair record: `[lat, lon]` locations (the drone
/// location is the footprint's vertex mean, as in the GTA files; tiles
/// their centres), the metadata and multimodal fields kept as extra
/// fields.
fn visloc_record(
    r: &crate::gta::PairRecord,
    index: &crate::tiles::TileIndex,
    tile_centres: &std::collections::HashMap<&str, [f64; 2]>,
) -> Result<crate::gta::VislocPairRecord> {
    let no_lon_lat = || {
        Error::params(format!(
            "frame {:?}: its location does not convert to lat/lon",
            r.drone_img_name
        ))
    };
    let tile_lat_lon = |names: &[String]| -> Result<Vec<[f64; 2]>> {
        names
            .iter()
            .map(|n| {
                tile_centres
                    .get(n.as_str())
                    .map(|&[lon, lat]| [lat, lon])
                    .ok_or_else(|| Error::params(format!("tile {n:?} has no lon/lat centre")))
            })
            .collect()
    };
    let mut extra = BTreeMap::new();
    let mut put = |key: &str, value: serde_json::Result<serde_json::Value>| -> Result<()> {
        let v = value.map_err(|e| Error::params(format!("cannot serialise {key}: {e}")))?;
        if !v.is_null() {
            extra.insert(key.to_owned(), v);
        }
        Ok(())
    };
    put("drone_metadata", serde_json::to_value(r.drone_metadata))?;
    put("drone_lidar_dir", serde_json::to_value(&r.drone_lidar_dir))?;
    put(
        "drone_lidar_name",
        serde_json::to_value(&r.drone_lidar_name),
    )?;
    put("drone_depth_dir", serde_json::to_value(&r.drone_depth_dir))?;
    put(
        "drone_depth_name",
        serde_json::to_value(&r.drone_depth_name),
    )?;
    put("drone_img_desc", serde_json::to_value(&r.drone_img_desc))?;
    Ok(crate::gta::VislocPairRecord {
        drone_img_dir: r.drone_img_dir.clone(),
        drone_img_name: r.drone_img_name.clone(),
        drone_loc_lat_lon: lat_lon_of_loc(index, r.drone_loc_x_y).ok_or_else(no_lon_lat)?,
        sate_img_dir: r.sate_img_dir.clone(),
        pair_pos_sate_img_list: r.pair_pos_sate_img_list.clone(),
        pair_pos_sate_weight_list: r.pair_pos_sate_weight_list.clone(),
        pair_pos_sate_loc_lat_lon_list: tile_lat_lon(&r.pair_pos_sate_img_list)?,
        pair_pos_semipos_sate_img_list: r.pair_pos_semipos_sate_img_list.clone(),
        pair_pos_semipos_sate_weight_list: r.pair_pos_semipos_sate_weight_list.clone(),
        pair_pos_semipos_sate_loc_lat_lon_list: tile_lat_lon(&r.pair_pos_semipos_sate_img_list)?,
        extra,
    })
}

impl Default for BuildParams {
    fn default() -> Self {
        Self {
            tiles: TileStage::default(),
            footprint: FootprintChoice::default(),
            pairing: crate::pairing::PairParams::default(),
            cloud: Some(CloudStage {
                crop: crate::cloud::CropParams::default(),
                sample: crate::cloud::SampleParams::default(),
                normalize: false,
            }),
            depth: Some(DepthStage {
                params: crate::depth::SplatParams::default(),
            }),
            split: SplitChoice::default(),
        }
    }
}

//! Real scenes: an orthophoto (one file or a mosaic of tiles) plus an
//! elevation source (DSM GeoTIFFs, a point cloud gridded to a DSM, or a
//! constant), sampled on demand.
//!
//! ## Map frame and units
//!
//! For a metric CRS (linear unit the metre, or a CRS known only by an EPSG
//! code) the scene's map frame is the CRS itself and [`SceneInfo::crs`]
//! keeps it. For a CRS in other linear units (e.g. Autzen: NAD83(HARN)
//! Oregon Lambert in international feet, `UNIT["foot",0.3048]`) the map
//! frame is the CRS coordinates scaled to metres: `x_m = x * k`,
//! `y_m = y * k` and, since vertical units are taken to be the horizontal
//! ones, `z_m = z * k`, with `k = `[`RealScene::metres_per_unit`];
//! `info().crs` is then `None` (the frame is no longer the CRS). Geographic
//! CRSs (degrees) are refused.
//!
//! ## Inputs
//!
//! * Ortho: GeoTIFF, or PNG/JPEG with a world file (and `.prj`), 8-bit, 1
//!   (grey), 2 (grey + alpha), 3 (RGB) or 4 (RGBA) bands; alpha 0 and pixels
//!   whose colour bands all equal the declared nodata value are no data. A
//!   list of files is a mosaic: tiles on one common pixel grid are sampled as
//!   one image (bilinear across tile seams), tiles on other grids are tried
//!   in list order.
//! * Elevation: [`RealElevation`]. DSM nodata becomes NaN.
//! * Coverage: by default the scene is where both the ortho and the
//!   elevation have data. With [`RealSceneParams::outside`] the scene is the
//!   whole ortho, and wherever the elevation source has no data (outside its
//!   coverage, or in holes the filling did not reach) the elevation is a
//!   constant or the source's ground level ([`OutsideElevation`]); e.g. the
//!   Autzen LiDAR covers 388 x 172 m of the 990 x 1337 m orthophoto.
//! * CRS: declared CRSs must agree (same EPSG code when both have one, else
//!   the same WKT text up to white space); an input that declares none takes
//!   the declared one of the others, else [`RealSceneParams::crs`].
//!
//! Colour and elevation are bilinear between pixel centres; invalid
//! neighbours are left out and the weights renormalised; a point whose own
//! pixel is invalid is black / NaN. The extent is the intersection of the
//! ortho and elevation extents (the ortho's with
//! [`RealSceneParams::outside`]); the native GSD is the ortho's pixel size.

use crate::scene::{MAX_WINDOW_PIXELS, Scene, SceneInfo, SceneWindow};
use crate::{Error, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use skyloc_core::crs::Crs;
use skyloc_core::raster::{GeoTransform, Raster};
use std::path::{Path, PathBuf};

/// Default hole-filling distance of gridded clouds, cells.
pub const DEFAULT_FILL_CELLS: usize = 3;
/// Largest DSM grid built from a cloud, cells.
const MAX_CLOUD_CELLS: usize = 1 << 26;
/// Percentile of the valid elevation samples taken as the ground level
/// ([`OutsideElevation::Ground`]): low enough to miss roofs and trees, above
/// the few lowest outliers.
pub const GROUND_PERCENTILE: f64 = 5.0;
/// Tolerance (pixels) for tiles to count as being on one pixel grid.
const GRID_TOLERANCE_PX: f64 = 1e-6;

/// Where the elevation of a real scene comes from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum RealElevation {
    /// Float DSM GeoTIFF(s) (band 0; nodata becomes NaN); a list is a
    /// mosaic.
    Dsm(Vec<PathBuf>),
    /// Any point cloud gridded to a DSM: per cell of `cell_m` metres the
    /// highest point (the surface), then holes filled (see
    /// [`RealSceneParams::fill_cells`]).
    Cloud {
        /// The cloud file (LAS/LAZ/PLY/PCD/XYZ/NPY).
        path: PathBuf,
        /// Cell size, metres.
        cell_m: f64,
    },
    /// A constant elevation, metres (the extent is the ortho's).
    Flat(f64),
}

/// The elevation used where the elevation source has no data (see the
/// module documentation, "Coverage").
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum OutsideElevation {
    /// A constant elevation, metres.
    Constant(f64),
    /// The source's ground level: the [`GROUND_PERCENTILE`]-th percentile of
    /// its valid samples, metres.
    Ground,
}

/// Inputs of a [`RealScene`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RealSceneParams {
    /// The ortho file(s); several = a mosaic of tiles.
    pub ortho: Vec<PathBuf>,
    /// The elevation source.
    pub elevation: RealElevation,
    /// The CRS assumed for inputs that declare none (e.g. a JPEG + world
    /// file without `.prj`).
    pub crs: Option<Crs>,
    /// Hole filling of gridded clouds: an empty cell takes the mean of its
    /// non-empty 8-neighbours, repeated this many times (so holes are filled
    /// up to this many cells from data, and the grid grows as far past the
    /// cloud's edge); cells farther away stay NaN.
    pub fill_cells: usize,
    /// The elevation where the DSM / gridded cloud has no data; `Some`
    /// makes the scene's extent the whole ortho. Ignored for
    /// [`RealElevation::Flat`].
    pub outside: Option<OutsideElevation>,
    /// The scene name; the first ortho's file stem when `None`.
    pub name: Option<String>,
}

impl Default for RealSceneParams {
    fn default() -> Self {
        Self {
            ortho: Vec::new(),
            elevation: RealElevation::Flat(0.0),
            crs: None,
            fill_cells: DEFAULT_FILL_CELLS,
            outside: None,
            name: None,
        }
    }
}

/// Tiles that share one pixel grid, sampled as one image.
#[derive(Debug, Clone)]
struct Grid<T> {
    /// The grid's transform (native units): the first tile's.
    geo: GeoTransform,
    /// Tiles with their integer offset `(col, row)` in the grid.
    tiles: Vec<(i64, i64, Raster<T>)>,
}

/// Rasters of one kind, grouped into grids, sampled bilinearly.
#[derive(Debug, Clone)]
struct Mosaic<T> {
    grids: Vec<Grid<T>>,
    /// Bounds of all tiles, native units.
    min: [f64; 2],
    max: [f64; 2],
}

/// How to read one pixel of a raster: up to 4 channels, `None` when invalid.
type Fetch<T> = fn(&Raster<T>, usize) -> Option<[f64; 4]>;

impl<T: Copy> Mosaic<T> {
    fn new(rasters: Vec<(PathBuf, Raster<T>)>) -> Result<Self> {
        let mut grids: Vec<Grid<T>> = Vec::new();
        let mut min = [f64::INFINITY; 2];
        let mut max = [f64::NEG_INFINITY; 2];
        for (path, r) in rasters {
            let Some(geo) = r.geo else {
                return Err(Error::Scene(format!(
                    "{}: the raster has no georeference (no GeoTIFF tags, no world file)",
                    path.display()
                )));
            };
            if r.width == 0 || r.height == 0 {
                return Err(Error::Scene(format!("{}: empty raster", path.display())));
            }
            if geo.map_to_pixel(0.0, 0.0).is_none() {
                return Err(Error::Scene(format!(
                    "{}: singular georeference {:?}",
                    path.display(),
                    geo.coeffs
                )));
            }
            let (lo, hi) = geo.bounds(r.width, r.height);
            for k in 0..2 {
                min[k] = min[k].min(lo[k]);
                max[k] = max[k].max(hi[k]);
            }
            let mut placed = None;
            for (gi, g) in grids.iter().enumerate() {
                if let Some(off) = grid_offset(&g.geo, &geo) {
                    placed = Some((gi, off));
                    break;
                }
            }
            match placed {
                Some((gi, (c, rr))) => {
                    if let Some(g) = grids.get_mut(gi) {
                        g.tiles.push((c, rr, r));
                    }
                }
                None => grids.push(Grid {
                    geo,
                    tiles: vec![(0, 0, r)],
                }),
            }
        }
        Ok(Self { grids, min, max })
    }

    /// Bilinear sample at native map coordinates; `None` when no grid has
    /// a valid pixel there.
    fn sample(&self, x: f64, y: f64, fetch: Fetch<T>) -> Option<[f64; 4]> {
        self.grids.iter().find_map(|g| g.sample(x, y, fetch))
    }
}

/// The integer pixel offset of `geo` in the grid of `base`, when both share
/// the same pixel axes and `geo`'s origin is on a pixel corner of `base`.
fn grid_offset(base: &GeoTransform, geo: &GeoTransform) -> Option<(i64, i64)> {
    let [_, a, b, _, c, d] = base.coeffs;
    let [_, a2, b2, _, c2, d2] = geo.coeffs;
    let scale = a.abs().max(b.abs()).max(c.abs()).max(d.abs());
    let same = [(a, a2), (b, b2), (c, c2), (d, d2)]
        .iter()
        .all(|(p, q)| (p - q).abs() <= 1e-9 * scale);
    if !same {
        return None;
    }
    let [x0, y0] = geo.pixel_to_map(0.0, 0.0);
    let [pc, pr] = base.map_to_pixel(x0, y0)?;
    let (rc, rr) = (pc.round(), pr.round());
    ((pc - rc).abs() < GRID_TOLERANCE_PX && (pr - rr).abs() < GRID_TOLERANCE_PX)
        .then_some((rc as i64, rr as i64))
}

impl<T: Copy> Grid<T> {
    /// The pixel `(col, row)` of the grid, when a tile holds it and it is
    /// valid.
    fn pixel(&self, col: i64, row: i64, fetch: Fetch<T>) -> Option<[f64; 4]> {
        for (co, ro, r) in &self.tiles {
            let (c, rr) = (col - co, row - ro);
            if c >= 0 && rr >= 0 && (c as usize) < r.width && (rr as usize) < r.height {
                return fetch(r, rr as usize * r.width + c as usize);
            }
        }
        None
    }

    fn sample(&self, x: f64, y: f64, fetch: Fetch<T>) -> Option<[f64; 4]> {
        let [col, row] = self.geo.map_to_pixel(x, y)?;
        if !(col.is_finite() && row.is_finite()) {
            return None;
        }
        self.pixel(col.floor() as i64, row.floor() as i64, fetch)?;
        let (u, v) = (col - 0.5, row - 0.5);
        let (c0, r0) = (u.floor(), v.floor());
        let (fu, fv) = (u - c0, v - r0);
        let (c0, r0) = (c0 as i64, r0 as i64);
        let mut sum = [0.0; 4];
        let mut weight = 0.0;
        for (c, r, w) in [
            (c0, r0, (1.0 - fu) * (1.0 - fv)),
            (c0 + 1, r0, fu * (1.0 - fv)),
            (c0, r0 + 1, (1.0 - fu) * fv),
            (c0 + 1, r0 + 1, fu * fv),
        ] {
            if w > 0.0
                && let Some(p) = self.pixel(c, r, fetch)
            {
                for k in 0..4 {
                    sum[k] += w * p[k];
                }
                weight += w;
            }
        }
        (weight > 0.0).then(|| sum.map(|s| s / weight))
    }
}

/// Colour of an 8-bit ortho pixel (`[r, g, b, 0]`), `None` for no data.
fn fetch_colour(r: &Raster<u8>, i: usize) -> Option<[f64; 4]> {
    let bands = r.bands;
    let px = r.data.get(i * bands..(i + 1) * bands)?;
    let (rgb, alpha) = match px {
        [g] => ([*g; 3], None),
        [g, a] => ([*g; 3], Some(*a)),
        [r, g, b] => ([*r, *g, *b], None),
        [r, g, b, a, ..] => ([*r, *g, *b], Some(*a)),
        _ => return None,
    };
    if alpha == Some(0) {
        return None;
    }
    if let Some(nd) = r.nodata
        && rgb.iter().all(|&c| f64::from(c) == nd)
    {
        return None;
    }
    Some([f64::from(rgb[0]), f64::from(rgb[1]), f64::from(rgb[2]), 0.0])
}

/// Elevation of a DSM pixel (band 0, NaN = no data).
fn fetch_z(r: &Raster<f32>, i: usize) -> Option<[f64; 4]> {
    let z = *r.data.get(i)?;
    z.is_finite().then(|| [f64::from(z), 0.0, 0.0, 0.0])
}

/// The elevation source: DSM tiles in native units (with the elevation in
/// metres where they have no data, if any), or a constant in metres.
#[derive(Debug, Clone)]
enum Elevation {
    Grid(Mosaic<f32>, Option<f64>),
    Flat(f64),
}

/// The `percentile`-th percentile (0-100) of the finite samples of
/// `rasters`: the sample of rank `round(percentile / 100 * (n - 1))` in
/// ascending order (numpy's `method="nearest"`); `None` when there is none.
fn percentile_of(rasters: &[(PathBuf, Raster<f32>)], percentile: f64) -> Option<f64> {
    let mut v: Vec<f32> = rasters
        .iter()
        .flat_map(|(_, r)| r.data.iter().copied().filter(|z| z.is_finite()))
        .collect();
    if v.is_empty() {
        return None;
    }
    let rank = ((percentile / 100.0 * (v.len() - 1) as f64).round() as usize).min(v.len() - 1);
    let (_, z, _) = v.select_nth_unstable_by(rank, f32::total_cmp);
    Some(f64::from(*z))
}

/// A scene from an ortho and an elevation source (see the module
/// documentation for the map frame and units). Labels are unknown.
#[derive(Debug, Clone)]
pub struct RealScene {
    info: SceneInfo,
    ortho: Mosaic<u8>,
    elevation: Elevation,
    mpu: f64,
}

/// Declared CRS of an input (empty CRSs count as undeclared).
fn declared(crs: &Option<Crs>) -> Option<&Crs> {
    crs.as_ref().filter(|c| !c.is_empty())
}

/// Metres per linear unit of a CRS: the `UNIT` / `LENGTHUNIT` of the
/// projected CRS in its WKT, 1 when it only has an EPSG code or states no
/// unit. Errors for geographic CRSs.
pub fn metres_per_unit_of(crs: &Crs) -> Result<f64> {
    const GEOGRAPHIC_EPSG: [u32; 6] = [4326, 4269, 4258, 4267, 4152, 4979];
    if let Some(code) = crs.epsg
        && GEOGRAPHIC_EPSG.contains(&code)
    {
        return Err(Error::Scene(format!(
            "{crs} is geographic (degrees); a projected CRS is needed"
        )));
    }
    let Some(wkt) = crs.wkt.as_deref() else {
        return Ok(1.0);
    };
    let mut wkt = wkt.trim();
    // A compound CRS: its first member is the horizontal one.
    for key in ["COMPD_CS[", "COMPOUNDCRS["] {
        if wkt
            .get(..key.len())
            .is_some_and(|h| h.eq_ignore_ascii_case(key))
        {
            let body = wkt.get(key.len()..).unwrap_or("");
            if let Some(pos) = body.find(|ch: char| ch.is_ascii_uppercase()) {
                wkt = &body[pos..];
            }
        }
    }
    let upper = wkt.to_ascii_uppercase();
    if ["GEOGCS[", "GEOGCRS[", "GEODCRS[", "GEOCCS["]
        .iter()
        .any(|k| upper.starts_with(k))
    {
        return Err(Error::Scene(format!(
            "{crs} is geographic (degrees); a projected CRS is needed"
        )));
    }
    Ok(linear_unit(wkt).unwrap_or(1.0))
}

/// The conversion factor of the last `UNIT`/`LENGTHUNIT` directly inside the
/// outermost WKT object, else of the first `LENGTHUNIT` one level deeper
/// (WKT2 axes).
fn linear_unit(wkt: &str) -> Option<f64> {
    let bytes = wkt.as_bytes();
    let mut depth = 0usize;
    let mut in_str = false;
    let mut direct: Option<f64> = None;
    let mut nested: Option<f64> = None;
    let mut i = 0;
    while i < bytes.len() {
        let ch = bytes.get(i).copied().unwrap_or(b' ');
        if ch == b'"' {
            in_str = !in_str;
        } else if !in_str {
            match ch {
                b'[' | b'(' => depth += 1,
                b']' | b')' => depth = depth.saturating_sub(1),
                _ => {
                    let rest = wkt.get(i..).unwrap_or("");
                    let starts_word = i == 0
                        || bytes
                            .get(i - 1)
                            .is_some_and(|p| !p.is_ascii_alphanumeric() && *p != b'_');
                    for key in ["UNIT[", "LENGTHUNIT["] {
                        if starts_word
                            && rest
                                .get(..key.len())
                                .is_some_and(|h| h.eq_ignore_ascii_case(key))
                        {
                            let body = rest.get(key.len()..).unwrap_or("");
                            let end = body.find(']').unwrap_or(body.len());
                            let factor = body[..end]
                                .split(',')
                                .nth(1)
                                .and_then(|s| s.trim().parse::<f64>().ok())
                                .filter(|f| f.is_finite() && *f > 0.0);
                            if depth == 1 {
                                if factor.is_some() {
                                    direct = factor;
                                }
                            } else if depth == 2 && nested.is_none() && key == "LENGTHUNIT[" {
                                nested = factor;
                            }
                        }
                    }
                }
            }
        }
        i += 1;
    }
    direct.or(nested)
}

/// Grid a cloud's highest points into a DSM (native units) and fill holes.
fn grid_cloud(
    path: &Path,
    cloud: skyloc_core::pointcloud::PointCloud,
    cell: f64,
    fill: usize,
) -> Result<Raster<f32>> {
    let pts: Vec<&[f64; 3]> = cloud
        .positions
        .iter()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .collect();
    if pts.is_empty() {
        return Err(Error::Scene(format!(
            "{}: the cloud has no finite point",
            path.display()
        )));
    }
    let mut min = [f64::INFINITY; 2];
    let mut max = [f64::NEG_INFINITY; 2];
    for p in &pts {
        for k in 0..2 {
            min[k] = min[k].min(p[k]);
            max[k] = max[k].max(p[k]);
        }
    }
    // Cells are aligned to multiples of `cell`, padded by `fill` cells.
    let pad = fill as f64;
    let c0 = (min[0] / cell).floor() - pad;
    let c1 = (max[0] / cell).floor() + pad;
    let r_bottom = (min[1] / cell).floor() - pad;
    let r_top = (max[1] / cell).floor() + pad;
    let (nx, ny) = (c1 - c0 + 1.0, r_top - r_bottom + 1.0);
    if !(nx * ny).is_finite() || nx * ny > MAX_CLOUD_CELLS as f64 {
        return Err(Error::Scene(format!(
            "{}: a {nx} x {ny} DSM at {cell} units per cell exceeds {MAX_CLOUD_CELLS} cells; use larger cells",
            path.display()
        )));
    }
    let (nx, ny) = (nx as usize, ny as usize);
    let (x0, y1) = (c0 * cell, (r_top + 1.0) * cell);
    let mut z = vec![f32::NAN; nx * ny];
    for p in &pts {
        let c = ((p[0] / cell).floor() - c0).clamp(0.0, (nx - 1) as f64) as usize;
        let r = (r_top - (p[1] / cell).floor()).clamp(0.0, (ny - 1) as f64) as usize;
        if let Some(v) = z.get_mut(r * nx + c) {
            let pz = p[2] as f32;
            if !(v.is_finite() && *v >= pz) {
                *v = pz;
            }
        }
    }
    for _ in 0..fill {
        let prev = z.clone();
        let mut changed = false;
        for r in 0..ny {
            for c in 0..nx {
                let i = r * nx + c;
                if prev.get(i).is_some_and(|v| v.is_finite()) {
                    continue;
                }
                let (mut s, mut n) = (0.0f64, 0u32);
                for dr in -1i64..=1 {
                    for dc in -1i64..=1 {
                        let (rr, cc) = (r as i64 + dr, c as i64 + dc);
                        if (dr, dc) == (0, 0)
                            || rr < 0
                            || cc < 0
                            || rr >= ny as i64
                            || cc >= nx as i64
                        {
                            continue;
                        }
                        if let Some(v) = prev.get(rr as usize * nx + cc as usize)
                            && v.is_finite()
                        {
                            s += f64::from(*v);
                            n += 1;
                        }
                    }
                }
                if n > 0
                    && let Some(v) = z.get_mut(i)
                {
                    *v = (s / f64::from(n)) as f32;
                    changed = true;
                }
            }
        }
        if !changed {
            break;
        }
    }
    let mut raster = Raster::new(nx, ny, 1, z)?;
    raster.geo = Some(GeoTransform::north_up(x0, y1, cell, cell));
    raster.crs = cloud.crs;
    Ok(raster)
}

impl RealScene {
    /// Reads the ortho and the elevation and checks that they fit together.
    pub fn open(params: &RealSceneParams) -> Result<Self> {
        if params.ortho.is_empty() {
            return Err(Error::params("no ortho file given"));
        }
        // Ortho tiles.
        let mut tiles = Vec::with_capacity(params.ortho.len());
        for p in &params.ortho {
            let r = skyloc_io::raster::read_u8(p)?;
            if !(1..=4).contains(&r.bands) {
                return Err(Error::Scene(format!(
                    "{}: {} bands; an ortho needs 1 (grey), 2 (grey + alpha), 3 (RGB) or 4 (RGBA)",
                    p.display(),
                    r.bands
                )));
            }
            tiles.push((p.clone(), r));
        }
        // CRS agreement among the inputs that declare one.
        let mut crs: Option<(Crs, PathBuf)> = None;
        let mut agree = |c: Option<&Crs>, path: &Path| -> Result<()> {
            let Some(c) = c else { return Ok(()) };
            match &crs {
                None => crs = Some((c.clone(), path.to_path_buf())),
                Some((first, fpath)) => {
                    if first.same_as(c) != Some(true) {
                        return Err(Error::Scene(format!(
                            "CRS mismatch: {} declares {first}, {} declares {c}",
                            fpath.display(),
                            path.display()
                        )));
                    }
                }
            }
            Ok(())
        };
        for (p, r) in &tiles {
            agree(declared(&r.crs), p)?;
        }
        let dsm: Option<Vec<(PathBuf, Raster<f32>)>> = match &params.elevation {
            RealElevation::Dsm(paths) => {
                if paths.is_empty() {
                    return Err(Error::params("RealElevation::Dsm without files"));
                }
                let mut v = Vec::with_capacity(paths.len());
                for p in paths {
                    let mut r = skyloc_io::raster::read_f32(p)?;
                    if r.bands != 1 {
                        r = Raster {
                            data: r.band(0).unwrap_or_default(),
                            bands: 1,
                            ..r
                        };
                    }
                    if let Some(nd) = r.nodata {
                        let nd = nd as f32;
                        for z in &mut r.data {
                            if *z == nd {
                                *z = f32::NAN;
                            }
                        }
                    }
                    agree(declared(&r.crs), p)?;
                    v.push((p.clone(), r));
                }
                Some(v)
            }
            RealElevation::Cloud { path, cell_m } => {
                if !(cell_m.is_finite() && *cell_m > 0.0) {
                    return Err(Error::params(format!(
                        "cloud cell_m {cell_m} must be positive"
                    )));
                }
                // The cloud's CRS decides the units of the cell size.
                let cloud = skyloc_io::pointcloud::read(path)?;
                agree(declared(&cloud.crs), path)?;
                let resolved = crs
                    .as_ref()
                    .map(|(c, _)| c.clone())
                    .or_else(|| params.crs.clone());
                let mpu = match &resolved {
                    Some(c) => metres_per_unit_of(c)?,
                    None => 1.0,
                };
                let r = grid_cloud(path, cloud, cell_m / mpu, params.fill_cells)?;
                Some(vec![(path.clone(), r)])
            }
            RealElevation::Flat(z) => {
                if !z.is_finite() {
                    return Err(Error::params(format!("flat elevation {z} must be finite")));
                }
                None
            }
        };
        let resolved = crs.map(|(c, _)| c).or_else(|| params.crs.clone());
        let mpu = match &resolved {
            Some(c) => metres_per_unit_of(c)?,
            None => 1.0,
        };
        let gsd_native = tiles
            .first()
            .and_then(|(_, r)| r.geo)
            .map(|g| {
                let [sx, sy] = g.pixel_size();
                sx.min(sy)
            })
            .unwrap_or(1.0);
        let ortho = Mosaic::new(tiles)?;
        let (mut min, mut max) = (ortho.min, ortho.max);
        let (elevation, z_range) = match (dsm, &params.elevation) {
            (Some(rasters), _) => {
                let mut lo = f64::INFINITY;
                let mut hi = f64::NEG_INFINITY;
                let names: Vec<String> = rasters
                    .iter()
                    .map(|(p, _)| p.display().to_string())
                    .collect();
                for (_, r) in &rasters {
                    if let Some((a, b)) = r.valid_range(0) {
                        lo = lo.min(a);
                        hi = hi.max(b);
                    }
                }
                if lo > hi {
                    return Err(Error::Scene(format!(
                        "{}: no valid elevation (all samples are nodata/NaN)",
                        names.join(", ")
                    )));
                }
                let outside = match params.outside {
                    None => None,
                    Some(OutsideElevation::Constant(z)) => {
                        if !z.is_finite() {
                            return Err(Error::params(format!(
                                "outside elevation {z} must be finite"
                            )));
                        }
                        Some(z)
                    }
                    Some(OutsideElevation::Ground) => {
                        percentile_of(&rasters, GROUND_PERCENTILE).map(|z| z * mpu)
                    }
                };
                let m = Mosaic::new(rasters)?;
                let (emin, emax) = (m.min, m.max);
                let (mut omin, mut omax) = (min, max);
                for k in 0..2 {
                    omin[k] = omin[k].max(emin[k]);
                    omax[k] = omax[k].min(emax[k]);
                }
                if !(omin[0] < omax[0] && omin[1] < omax[1]) {
                    return Err(Error::Scene(format!(
                        "the ortho ({:?}..{:?}) and the elevation {} ({emin:?}..{emax:?}) do not overlap",
                        ortho.min,
                        ortho.max,
                        names.join(", ")
                    )));
                }
                if outside.is_none() {
                    (min, max) = (omin, omax);
                }
                if let Some(z) = outside {
                    lo = lo.min(z / mpu);
                    hi = hi.max(z / mpu);
                }
                (Elevation::Grid(m, outside), (lo * mpu, hi * mpu))
            }
            (None, RealElevation::Flat(z)) => (Elevation::Flat(*z), (*z, *z)),
            (None, _) => return Err(Error::params("elevation source without data")),
        };
        let name = params.name.clone().unwrap_or_else(|| {
            params
                .ortho
                .first()
                .and_then(|p| p.file_stem())
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "real".to_string())
        });
        let metric = (mpu - 1.0).abs() < 1e-12;
        let info = SceneInfo {
            name,
            min: [min[0] * mpu, min[1] * mpu],
            max: [max[0] * mpu, max[1] * mpu],
            gsd: gsd_native * mpu,
            height_range: z_range,
            crs: if metric { resolved } else { None },
            has_labels: false,
        };
        Ok(Self {
            info,
            ortho,
            elevation,
            mpu,
        })
    }

    /// Metres per CRS unit: 1 for metric CRSs, 0.3048 for international
    /// feet, ... (map-frame coordinates are CRS coordinates times this).
    pub fn metres_per_unit(&self) -> f64 {
        self.mpu
    }

    /// Elevation in metres at native map coordinates.
    fn z_metres(&self, xn: f64, yn: f64) -> Option<f64> {
        match &self.elevation {
            Elevation::Grid(m, outside) => m
                .sample(xn, yn, fetch_z)
                .map(|v| v[0] * self.mpu)
                .or(*outside),
            Elevation::Flat(z) => Some(*z),
        }
    }
}

impl Scene for RealScene {
    fn info(&self) -> &SceneInfo {
        &self.info
    }

    fn window(&self, min: [f64; 2], max: [f64; 2], gsd: f64) -> Result<SceneWindow> {
        let (origin, width, height) = SceneWindow::grid(min, max, gsd, MAX_WINDOW_PIXELS)?;
        let n = width * height;
        let mut rgb = vec![[0u8; 3]; n];
        let mut elevation = vec![f32::NAN; n];
        if width > 0 {
            rgb.par_chunks_mut(width)
                .zip(elevation.par_chunks_mut(width))
                .enumerate()
                .for_each(|(row, (rgb_row, z_row))| {
                    let y = origin[1] - (row as f64 + 0.5) * gsd;
                    for (col, (c, z)) in rgb_row.iter_mut().zip(z_row.iter_mut()).enumerate() {
                        let x = origin[0] + (col as f64 + 0.5) * gsd;
                        if !self.info.contains(x, y) {
                            continue;
                        }
                        let (xn, yn) = (x / self.mpu, y / self.mpu);
                        if let Some(v) = self.ortho.sample(xn, yn, fetch_colour) {
                            *c = [v[0], v[1], v[2]].map(|s| s.round().clamp(0.0, 255.0) as u8);
                        }
                        if let Some(zm) = self.z_metres(xn, yn) {
                            *z = zm as f32;
                        }
                    }
                });
        }
        Ok(SceneWindow {
            origin,
            gsd,
            width,
            height,
            rgb,
            elevation,
            labels: None,
        })
    }

    fn height_at(&self, x: f64, y: f64) -> Option<f64> {
        if !(x.is_finite() && y.is_finite() && self.info.contains(x, y)) {
            return None;
        }
        self.z_metres(x / self.mpu, y / self.mpu)
    }
}

#[cfg(test)]
mod tests;

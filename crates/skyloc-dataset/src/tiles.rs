//! Multi-zoom map tiles (`spec-dataset.md` §3): the GTA-UAV scheme, the
//! UAV-VisLoc pyramid and Web Mercator z/x/y, with a serialisable
//! [`TileIndex`].
//!
//! ## Frames
//!
//! Every tile has its outline in the **map frame** of the [`MapSource`]:
//! the map's georeferenced frame (e.g. UTM metres, y north), or, for a map
//! without georeference (the GTA-UAV mosaic), its full-resolution pixel
//! frame (x right, y down: the "satellite pixel" frame of §1). Footprints
//! passed to [`crate::pairing`] must be in the same frame. The **loc
//! frame** of pair files is derived by [`LocTransform`]: `0.45 * sate_px`
//! for GTA-UAV maps, metres from the map's top-left corner with y south for
//! georeferenced maps (see the crate docs).
//!
//! ## Resampling
//!
//! Tiles are made by exact area-weighted (box) resampling of the source
//! pixels onto the tile pixels, with alpha-weighted colours (transparent
//! source pixels do not bleed into their neighbours), summed in a fixed
//! order: the output does not depend on the number of threads. Web Mercator
//! tiles are resampled by a fixed supersampling grid of nearest samples.
//!
//! ## GTA-UAV scheme and non-square maps
//!
//! The reference resizes its square 24576 px mosaic to `256 * 2^z` px. A
//! non-square map is padded (transparent, at the right / bottom) to the
//! square of side `max(W, H)` before resizing, so that tiles stay square on
//! the ground; tiles entirely in the padding are not written.

use crate::{Error, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use skyloc_core::crs::Crs;
use skyloc_core::geodesy::{self as webmerc, UtmZone, lon_lat_to_utm_zone, utm_to_lon_lat};
use skyloc_core::raster::{GeoTransform, Raster};
use std::collections::HashMap;
use std::path::Path;
use std::sync::OnceLock;

mod grid;
pub(crate) use grid::SpatialGrid;

/// The zoom levels GTA-UAV publishes.
pub const GTA_ZOOMS: [u32; 4] = [4, 5, 6, 7];

/// Tile side in pixels of every scheme of the reference.
pub const TILE_PX: u32 = 256;
/// GTA-UAV "metres" per satellite pixel (`loc = 0.45 * sate_px`).
pub const GTA_LOC_PER_PX: f64 = 0.45;
/// Channels of the tiles in memory (RGBA).
const RGBA: usize = 4;
/// Largest tile side accepted, pixels.
const MAX_TILE_PX: u32 = 8192;
/// Largest zoom accepted for the GTA and Web Mercator schemes.
const MAX_ZOOM: u32 = 24;
/// Web Mercator supersampling: at most this many samples per axis per pixel.
const MAX_SUPERSAMPLE: usize = 4;
/// Relative tolerance for pixel sizes of mosaic parts to be "the same".
const PIXEL_SIZE_RTOL: f64 = 1e-9;
/// Tolerance (pixels) for mosaic parts to lie on a common pixel grid.
const GRID_ALIGN_TOL_PX: f64 = 1e-6;
/// Fully opaque alpha.
const OPAQUE: u8 = 255;

/// How the tiles are cut and named.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum TileScheme {
    /// GTA-UAV: for each zoom the (square-padded) map resized to
    /// `256 * 2^z` px and cut into 256 px tiles named `{z}_{0}_{x}_{y}.png`.
    Gta {
        /// Zoom levels (GTA-UAV uses 4, 5, 6, 7).
        zooms: Vec<u32>,
    },
    /// UAV-VisLoc: zooms `0..=max_zoom`, `max_zoom = ceil(log2(max(H,W) /
    /// 256))` at full resolution, each level the map resized to
    /// `ceil(W / 2^(max_zoom - z))` x `ceil(H / ...)`, names
    /// `{area}_{z}_{x:03}_{y:03}.png`.
    VisLoc {
        /// The area (region) name, e.g. `"01"`.
        area: String,
    },
    /// Web Mercator (slippy map) tiles `{z}/{x}/{y}.png`; needs a map whose
    /// CRS converts to lon/lat (UTM EPSG 326xx / 327xx, or EPSG:4326).
    WebMercator {
        /// Zoom levels.
        zooms: Vec<u32>,
    },
}

/// How pair-file locations (the "loc" frame) relate to the map frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum LocConvention {
    /// GTA-UAV for maps without georeference, map metres otherwise.
    #[default]
    Auto,
    /// `loc = 0.45 * map` (the map frame must be satellite pixels).
    GtaUav,
    /// Metres from the map's top-left corner, x east, y south.
    MapMetres,
}

/// `loc = (map - origin) * scale`, per axis.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LocTransform {
    /// Map-frame point that is loc `(0, 0)`.
    pub origin: [f64; 2],
    /// Per-axis scale (negative flips the axis).
    pub scale: [f64; 2],
}

impl LocTransform {
    /// Loc of a map-frame point.
    pub fn loc_from_map(&self, p: [f64; 2]) -> [f64; 2] {
        [
            (p[0] - self.origin[0]) * self.scale[0],
            (p[1] - self.origin[1]) * self.scale[1],
        ]
    }

    /// Map-frame point of a loc (the inverse of
    /// [`loc_from_map`](Self::loc_from_map)).
    pub fn map_from_loc(&self, l: [f64; 2]) -> [f64; 2] {
        [
            l[0] / self.scale[0] + self.origin[0],
            l[1] / self.scale[1] + self.origin[1],
        ]
    }
}

/// Parameters of [`cut_tiles`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TileParams {
    /// Tile side in pixels (256 in the reference).
    pub tile_px: u32,
    /// Do not write fully transparent / nodata tiles (the reference does
    /// not).
    pub skip_transparent: bool,
    /// GTA-UAV compatibility: drop the last row and column of tiles at every
    /// level (the reference's `>=` bound).
    pub drop_last_row_col: bool,
    /// Texture filter: tiles whose grey-level Shannon entropy (bits, over
    /// opaque pixels) is below this are not written (recorded in
    /// [`TileIndex::filtered`]). `None` = no filter.
    pub min_entropy: Option<f64>,
    /// The loc convention of the index.
    pub loc: LocConvention,
    /// Write the PNG files (false: only compute the index and contents'
    /// statistics, for dry runs).
    pub write: bool,
}

impl Default for TileParams {
    fn default() -> Self {
        Self {
            tile_px: TILE_PX,
            skip_transparent: true,
            drop_last_row_col: false,
            min_entropy: None,
            loc: LocConvention::Auto,
            write: true,
        }
    }
}

impl TileParams {
    /// The GTA-UAV compatibility settings: 256 px tiles, transparent tiles
    /// skipped, the last row and column dropped, GTA-UAV loc frame, no
    /// texture filter.
    pub fn gta_uav() -> Self {
        Self {
            drop_last_row_col: true,
            loc: LocConvention::GtaUav,
            ..Self::default()
        }
    }
}

/// One tile of a [`TileIndex`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TileRecord {
    /// File name relative to the tile folder (`4_0_3_5.png`, `01_7_014_014.png`, `12/655/1583.png`).
    pub name: String,
    /// Zoom level.
    pub zoom: u32,
    /// Column index.
    pub x: u32,
    /// Row index (growing southwards).
    pub y: u32,
    /// Tile centre in the loc frame.
    pub center_loc: [f64; 2],
    /// Tile centre `[lon, lat]`, when the map CRS converts to lon/lat.
    pub center_lon_lat: Option<[f64; 2]>,
    /// Axis-aligned bounds `[min, max]` of the tile in the map frame.
    pub bounds: [[f64; 2]; 2],
    /// The tile outline in the map frame, counter-clockwise (for GTA /
    /// VisLoc equal to `bounds`; a slightly curved quad for Web Mercator).
    pub corners: [[f64; 2]; 4],
    /// Whether `corners` is exactly the axis-aligned `bounds`.
    pub axis_aligned: bool,
    /// Grey-level Shannon entropy (bits) of the tile, when computed.
    pub entropy: Option<f64>,
}

/// The regular tile grid of one zoom level (GTA / VisLoc schemes), in
/// full-resolution source pixels.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TileLevel {
    /// Zoom level.
    pub zoom: u32,
    /// Tile size along x and y in full-resolution source pixels.
    pub tile_src_px: [f64; 2],
    /// Number of tile columns and rows of the level (before any dropping).
    pub cols: u32,
    /// Number of tile rows.
    pub rows: u32,
}

/// The tiles of one map.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TileIndex {
    /// The scheme they were cut with.
    pub scheme: TileScheme,
    /// Full-resolution map size `[width, height]`, pixels.
    pub map_size_px: [usize; 2],
    /// Pixel-to-map transform of the full-resolution map (identity for
    /// maps without georeference).
    pub geo: GeoTransform,
    /// The map CRS, when known.
    pub crs: Option<Crs>,
    /// Map frame to loc frame.
    pub loc: LocTransform,
    /// Regular grids per zoom (empty for Web Mercator).
    pub levels: Vec<TileLevel>,
    /// The written tiles (the gallery), sorted by zoom, x, y.
    pub tiles: Vec<TileRecord>,
    /// Tiles removed by the texture filter (not written, not paired).
    pub filtered: Vec<TileRecord>,
    #[serde(skip)]
    cache: OnceLock<IndexCache>,
}

/// Lookup structures built on first use.
#[derive(Debug, Clone)]
pub(crate) struct IndexCache {
    /// `(zoom, x, y)` to tile position.
    pub(crate) by_key: HashMap<(u32, u32, u32), usize>,
    /// Uniform-grid spatial index over tile bounds.
    pub(crate) grid: SpatialGrid,
}

impl PartialEq for TileIndex {
    fn eq(&self, o: &Self) -> bool {
        self.scheme == o.scheme
            && self.map_size_px == o.map_size_px
            && self.geo == o.geo
            && self.crs == o.crs
            && self.loc == o.loc
            && self.levels == o.levels
            && self.tiles == o.tiles
            && self.filtered == o.filtered
    }
}

const IDENTITY: GeoTransform = GeoTransform {
    coeffs: [0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
};

impl TileIndex {
    /// An index from its parts; tiles are sorted by (zoom, x, y).
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        scheme: TileScheme,
        map_size_px: [usize; 2],
        geo: GeoTransform,
        crs: Option<Crs>,
        loc: LocTransform,
        levels: Vec<TileLevel>,
        mut tiles: Vec<TileRecord>,
        filtered: Vec<TileRecord>,
    ) -> Self {
        tiles.sort_by_key(|t| (t.zoom, t.x, t.y));
        let mut filtered = filtered;
        filtered.sort_by_key(|t| (t.zoom, t.x, t.y));
        Self {
            scheme,
            map_size_px,
            geo,
            crs,
            loc,
            levels,
            tiles,
            filtered,
            cache: OnceLock::new(),
        }
    }

    /// Joins the indices of the parts of one cut ([`cut_tiles_part`]):
    /// the tiles and filtered tiles of all parts, sorted by (zoom, x, y).
    /// The result equals the index of the whole cut.
    ///
    /// Errors when there is no part, when the parts disagree on the scheme,
    /// map, georeference, CRS, loc frame or levels (they come from other
    /// cuts), or when two parts hold the same tile.
    pub fn merge(parts: Vec<TileIndex>) -> Result<TileIndex> {
        let mut parts = parts.into_iter();
        let Some(first) = parts.next() else {
            return Err(Error::params("tiles: no tile index to merge"));
        };
        let TileIndex {
            scheme,
            map_size_px,
            geo,
            crs,
            loc,
            levels,
            mut tiles,
            mut filtered,
            ..
        } = first;
        for (k, p) in parts.enumerate() {
            if p.scheme != scheme
                || p.map_size_px != map_size_px
                || p.geo != geo
                || p.crs != crs
                || p.loc != loc
                || p.levels != levels
            {
                return Err(Error::params(format!(
                    "tiles: part {} of the merge was cut from another map or scheme",
                    k + 1
                )));
            }
            tiles.extend(p.tiles);
            filtered.extend(p.filtered);
        }
        let mut keys: Vec<(u32, u32, u32)> = tiles
            .iter()
            .chain(&filtered)
            .map(|t| (t.zoom, t.x, t.y))
            .collect();
        keys.sort_unstable();
        if let Some(w) = keys.windows(2).find(|w| w[0] == w[1]) {
            return Err(Error::params(format!(
                "tiles: two parts of the merge hold tile (zoom {}, x {}, y {})",
                w[0].0, w[0].1, w[0].2
            )));
        }
        Ok(TileIndex::new(
            scheme,
            map_size_px,
            geo,
            crs,
            loc,
            levels,
            tiles,
            filtered,
        ))
    }

    /// The layout of the GTA-UAV scheme on a square map of `map_px` pixels
    /// without georeference (the published dataset: `map_px = 24576`), every
    /// tile assumed present (no image is read): for the re-pairing of
    /// published files and for benchmarks. `drop_last_row_col` as in
    /// [`TileParams`].
    pub fn gta_layout(map_px: usize, zooms: &[u32], drop_last_row_col: bool) -> Result<Self> {
        let loc = LocTransform {
            origin: [0.0, 0.0],
            scale: [GTA_LOC_PER_PX, GTA_LOC_PER_PX],
        };
        let mut levels = Vec::new();
        let mut tiles = Vec::new();
        for &z in zooms {
            let level = gta_level(z, map_px, map_px)?;
            let (cols, rows) = kept_counts(&level, drop_last_row_col);
            for x in 0..cols {
                for y in 0..rows {
                    tiles.push(make_record(
                        &level,
                        &IDENTITY,
                        &loc,
                        None,
                        gta_name(z, x, y),
                        x,
                        y,
                    ));
                }
            }
            levels.push(level);
        }
        Ok(Self::new(
            TileScheme::Gta {
                zooms: zooms.to_vec(),
            },
            [map_px, map_px],
            IDENTITY,
            None,
            loc,
            levels,
            tiles,
            Vec::new(),
        ))
    }

    /// Keep only the tiles whose file exists in `dir` (the gallery is every
    /// tile file that exists, §3).
    pub fn retain_existing(&mut self, dir: &Path) {
        self.tiles.retain(|t| dir.join(&t.name).is_file());
        self.cache = OnceLock::new();
    }

    /// Map frame to loc frame.
    pub fn loc_from_map(&self, p: [f64; 2]) -> [f64; 2] {
        self.loc.loc_from_map(p)
    }

    /// The tile with this zoom and position, if present.
    pub fn find(&self, zoom: u32, x: u32, y: u32) -> Option<usize> {
        self.cache().by_key.get(&(zoom, x, y)).copied()
    }

    /// The level grid of a zoom, if the scheme has regular levels.
    pub fn level(&self, zoom: u32) -> Option<&TileLevel> {
        self.levels.iter().find(|l| l.zoom == zoom)
    }

    pub(crate) fn cache(&self) -> &IndexCache {
        self.cache.get_or_init(|| IndexCache {
            by_key: self
                .tiles
                .iter()
                .enumerate()
                .map(|(i, t)| ((t.zoom, t.x, t.y), i))
                .collect(),
            grid: SpatialGrid::build(&self.tiles),
        })
    }

    /// Read an index written by [`write_json`](Self::write_json).
    pub fn read_json(path: &Path) -> Result<Self> {
        let text = skyloc_core::fsutil::read_text(path)?;
        let mut idx: Self = serde_json::from_str(&text)
            .map_err(|e| Error::input(path, format!("not a tile index: {e}")))?;
        idx.tiles.sort_by_key(|t| (t.zoom, t.x, t.y));
        Ok(idx)
    }

    /// Write the index as pretty JSON, atomically.
    pub fn write_json(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| Error::input(path, format!("cannot serialise tile index: {e}")))?;
        skyloc_core::fsutil::write_bytes_atomic(path, text.as_bytes())?;
        Ok(())
    }
}

/// GTA name `{z}_{0}_{x}_{y}.png`.
pub fn gta_name(z: u32, x: u32, y: u32) -> String {
    format!("{z}_0_{x}_{y}.png")
}

/// UAV-VisLoc name `{area}_{z}_{x:03}_{y:03}.png`.
pub fn visloc_name(area: &str, z: u32, x: u32, y: u32) -> String {
    format!("{area}_{z}_{x:03}_{y:03}.png")
}

fn gta_level(z: u32, w: usize, h: usize) -> Result<TileLevel> {
    if z > MAX_ZOOM {
        return Err(Error::params(format!("tiles: zoom {z} above {MAX_ZOOM}")));
    }
    let side = w.max(h) as f64;
    let n = 1u32 << z;
    let t = side / f64::from(n);
    Ok(TileLevel {
        zoom: z,
        tile_src_px: [t, t],
        cols: n,
        rows: n,
    })
}

fn kept_counts(level: &TileLevel, drop_last: bool) -> (u32, u32) {
    if drop_last {
        (level.cols.saturating_sub(1), level.rows.saturating_sub(1))
    } else {
        (level.cols, level.rows)
    }
}

/// Bounds and outline from 4 map-frame corners.
fn outline(pts: [[f64; 2]; 4]) -> ([[f64; 2]; 2], [[f64; 2]; 4]) {
    let mut min = [f64::INFINITY; 2];
    let mut max = [f64::NEG_INFINITY; 2];
    for p in pts {
        for k in 0..2 {
            min[k] = min[k].min(p[k]);
            max[k] = max[k].max(p[k]);
        }
    }
    let hull = skyloc_core::polygon::Polygon::convex_hull(&pts);
    let mut corners = pts;
    if hull.len() == 4 {
        for (c, v) in corners.iter_mut().zip(&hull.vertices) {
            *c = *v;
        }
    }
    ([min, max], corners)
}

fn make_record(
    level: &TileLevel,
    geo: &GeoTransform,
    loc: &LocTransform,
    crs: Option<&Crs>,
    name: String,
    x: u32,
    y: u32,
) -> TileRecord {
    let [tx, ty] = level.tile_src_px;
    let (c0, r0) = (f64::from(x) * tx, f64::from(y) * ty);
    let (c1, r1) = (c0 + tx, r0 + ty);
    let pts = [
        geo.pixel_to_map(c0, r0),
        geo.pixel_to_map(c1, r0),
        geo.pixel_to_map(c1, r1),
        geo.pixel_to_map(c0, r1),
    ];
    let (bounds, corners) = outline(pts);
    let center = geo.pixel_to_map((c0 + c1) / 2.0, (r0 + r1) / 2.0);
    TileRecord {
        name,
        zoom: level.zoom,
        x,
        y,
        center_loc: loc.loc_from_map(center),
        center_lon_lat: crs.and_then(|c| map_to_lon_lat(c, center)),
        bounds,
        corners,
        axis_aligned: geo.coeffs[2] == 0.0 && geo.coeffs[4] == 0.0,
        entropy: None,
    }
}

/// How a CRS converts to lon/lat.
#[derive(Debug, Clone, Copy)]
enum Geographic {
    Utm(UtmZone),
    LonLat,
}

/// EPSG:4326, geographic WGS 84 (map x = lon, y = lat).
const EPSG_WGS84: u32 = 4326;

fn geographic(crs: &Crs) -> Option<Geographic> {
    if crs.epsg == Some(EPSG_WGS84) {
        return Some(Geographic::LonLat);
    }
    let (zone, north) = crs
        .utm_zone()
        .or_else(|| crs.wkt.as_deref().and_then(utm_from_wkt))?;
    UtmZone::new(zone, north).ok().map(Geographic::Utm)
}

/// The numeric value of `PARAMETER["name", v]` in a WKT (case-insensitive).
fn wkt_param(wkt: &str, name: &str) -> Option<f64> {
    let lower = wkt.to_ascii_lowercase();
    let key = format!("\"{name}\"");
    let at = lower.find(&key)? + key.len();
    let rest = lower.get(at..)?.trim_start().strip_prefix(',')?;
    let end = rest.find(']')?;
    rest.get(..end)?.trim().parse().ok()
}

/// UTM zone of a WKT without an EPSG code: a WGS 84 transverse Mercator
/// with UTM parameters (k0 0.9996, false easting 500000, false northing 0
/// or 10000000, latitude of origin 0, a zone's central meridian).
fn utm_from_wkt(wkt: &str) -> Option<(u8, bool)> {
    let lower = wkt.to_ascii_lowercase();
    if !lower.contains("transverse_mercator")
        || !(lower.contains("wgs 84") || lower.contains("wgs_1984") || lower.contains("wgs84"))
    {
        return None;
    }
    let cm = wkt_param(wkt, "central_meridian")?;
    let k0 = wkt_param(wkt, "scale_factor")?;
    let fe = wkt_param(wkt, "false_easting")?;
    let fne = wkt_param(wkt, "false_northing")?;
    let lat0 = wkt_param(wkt, "latitude_of_origin").unwrap_or(0.0);
    let zone = (cm + 183.0) / 6.0;
    let utm = (k0 - 0.9996).abs() < 1e-12
        && fe == 500_000.0
        && lat0 == 0.0
        && (zone - zone.round()).abs() < 1e-9
        && (1.0..=60.0).contains(&zone.round());
    if !utm {
        return None;
    }
    let north = if fne == 0.0 {
        true
    } else if fne == 10_000_000.0 {
        false
    } else {
        return None;
    };
    Some((zone.round() as u8, north))
}

fn map_to_lon_lat(crs: &Crs, p: [f64; 2]) -> Option<[f64; 2]> {
    match geographic(crs)? {
        Geographic::LonLat => Some(p),
        Geographic::Utm(z) => {
            let g = utm_to_lon_lat(p[0], p[1], z);
            Some([g.lon, g.lat])
        }
    }
}

/// Converts map coordinates between two CRSs that convert to lon/lat
/// (WGS 84 UTM zones and EPSG:4326), through lon/lat: e.g. footprints from
/// a flight's UTM frame into the frame of a lon/lat satellite map.
#[derive(Debug, Clone, Copy)]
pub struct CrsTransform {
    from: Geographic,
    to: Geographic,
}

impl CrsTransform {
    /// The conversion from `from` to `to`; `None` when either does not
    /// convert to lon/lat.
    pub fn new(from: &Crs, to: &Crs) -> Option<Self> {
        Some(Self {
            from: geographic(from)?,
            to: geographic(to)?,
        })
    }

    /// `p` (x, y of `from`) in `to`.
    pub fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let [lon, lat] = match self.from {
            Geographic::LonLat => p,
            Geographic::Utm(z) => {
                let g = utm_to_lon_lat(p[0], p[1], z);
                [g.lon, g.lat]
            }
        };
        lon_lat_to_map(self.to, lon, lat)
    }
}

/// Lon/lat degrees of map coordinates `p` of `crs`; `None` when the CRS
/// does not convert to lon/lat.
pub fn lon_lat_of(crs: &Crs, p: [f64; 2]) -> Option<[f64; 2]> {
    map_to_lon_lat(crs, p)
}

fn lon_lat_to_map(g: Geographic, lon: f64, lat: f64) -> [f64; 2] {
    match g {
        Geographic::LonLat => [lon, lat],
        Geographic::Utm(z) => {
            let p = lon_lat_to_utm_zone(lon, lat, z);
            [p.easting, p.northing]
        }
    }
}

// ---------------------------------------------------------------------------
// Map sources
// ---------------------------------------------------------------------------

/// One raster of a [`MapSource`] and its place in the mosaic.
#[derive(Debug, Clone)]
struct Part {
    raster: Raster<u8>,
    col0: usize,
    row0: usize,
}

/// An RGB(A) map made of one or several rasters on a common pixel grid
/// (e.g. the four GeoTIFF quadrants of one orthophoto), read as one mosaic.
///
/// Pixels are converted to RGBA: 1 band = grey, 2 = grey + alpha, 3 = RGB,
/// 4 = RGBA (more bands: the first 3 as RGB). A pixel whose colour bands all
/// equal the raster's nodata value is transparent, as is every mosaic pixel
/// that no part covers. Where parts overlap, the later part's opaque pixels
/// win.
#[derive(Debug, Clone)]
pub struct MapSource {
    parts: Vec<Part>,
    width: usize,
    height: usize,
    geo: Option<GeoTransform>,
    crs: Option<Crs>,
}

impl MapSource {
    /// A map from a single raster.
    pub fn from_raster(raster: Raster<u8>) -> Result<Self> {
        Self::from_rasters(vec![raster])
    }

    /// A mosaic of rasters: all georeferenced, north-up (no rotation terms),
    /// same pixel size, same CRS, offsets a whole number of pixels. A single
    /// raster needs no georeference.
    pub fn from_rasters(rasters: Vec<Raster<u8>>) -> Result<Self> {
        if rasters.is_empty() {
            return Err(Error::params("map source: no rasters"));
        }
        for (i, r) in rasters.iter().enumerate() {
            if r.width == 0 || r.height == 0 || r.bands == 0 {
                return Err(Error::params(format!("map source: raster {i} is empty")));
            }
            if r.data.len() != r.width * r.height * r.bands {
                return Err(Error::params(format!(
                    "map source: raster {i} has {} samples for {} x {} x {}",
                    r.data.len(),
                    r.width,
                    r.height,
                    r.bands
                )));
            }
        }
        if rasters.len() == 1 {
            let mut rasters = rasters;
            let Some(r) = rasters.pop() else {
                return Err(Error::params("map source: no rasters"));
            };
            if let Some(g) = &r.geo {
                check_north_up(g, 0)?;
            }
            return Ok(Self {
                width: r.width,
                height: r.height,
                geo: r.geo,
                crs: r.crs.clone(),
                parts: vec![Part {
                    raster: r,
                    col0: 0,
                    row0: 0,
                }],
            });
        }
        let mut geos = Vec::with_capacity(rasters.len());
        for (i, r) in rasters.iter().enumerate() {
            let Some(g) = r.geo else {
                return Err(Error::params(format!(
                    "map source: raster {i} of a mosaic has no georeference"
                )));
            };
            check_north_up(&g, i)?;
            geos.push(g);
        }
        let g0 = geos[0];
        let (sx, sy) = (g0.coeffs[1], g0.coeffs[5]);
        for (i, g) in geos.iter().enumerate() {
            let same = |a: f64, b: f64| (a - b).abs() <= PIXEL_SIZE_RTOL * a.abs().max(b.abs());
            if !same(g.coeffs[1], sx) || !same(g.coeffs[5], sy) {
                return Err(Error::params(format!(
                    "map source: raster {i} pixel size ({}, {}) differs from raster 0 ({sx}, {sy})",
                    g.coeffs[1], g.coeffs[5]
                )));
            }
            if rasters[i].crs != rasters[0].crs {
                return Err(Error::params(format!(
                    "map source: raster {i} CRS {} differs from raster 0 ({})",
                    skyloc_core::crs::label(rasters[i].crs.as_ref()),
                    skyloc_core::crs::label(rasters[0].crs.as_ref())
                )));
            }
        }
        // Top-left of the mosaic in pixel units of raster 0's grid.
        let offs: Vec<[f64; 2]> = geos
            .iter()
            .map(|g| {
                [
                    (g.coeffs[0] - g0.coeffs[0]) / sx,
                    (g.coeffs[3] - g0.coeffs[3]) / sy,
                ]
            })
            .collect();
        let mut min = [f64::INFINITY; 2];
        for o in &offs {
            min[0] = min[0].min(o[0]);
            min[1] = min[1].min(o[1]);
        }
        let mut parts = Vec::with_capacity(rasters.len());
        let (mut w, mut h) = (0usize, 0usize);
        for (i, (r, o)) in rasters.into_iter().zip(&offs).enumerate() {
            let (c, rr) = (o[0] - min[0], o[1] - min[1]);
            if (c - c.round()).abs() > GRID_ALIGN_TOL_PX
                || (rr - rr.round()).abs() > GRID_ALIGN_TOL_PX
            {
                return Err(Error::params(format!(
                    "map source: raster {i} is not on the pixel grid of raster 0 (offset {c}, {rr} px)"
                )));
            }
            let (col0, row0) = (c.round() as usize, rr.round() as usize);
            w = w.max(col0 + r.width);
            h = h.max(row0 + r.height);
            parts.push(Part {
                raster: r,
                col0,
                row0,
            });
        }
        let geo = GeoTransform {
            coeffs: [
                g0.coeffs[0] + min[0] * sx,
                sx,
                0.0,
                g0.coeffs[3] + min[1] * sy,
                0.0,
                sy,
            ],
        };
        let crs = parts[0].raster.crs.clone();
        Ok(Self {
            parts,
            width: w,
            height: h,
            geo: Some(geo),
            crs,
        })
    }

    /// Mosaic width, pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Mosaic height, pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Pixel-to-map transform of the mosaic, when georeferenced.
    pub fn geo(&self) -> Option<GeoTransform> {
        self.geo
    }

    /// The map CRS, when known.
    pub fn crs(&self) -> Option<&Crs> {
        self.crs.as_ref()
    }

    /// Pixel-to-map transform, identity when not georeferenced.
    fn geo_or_identity(&self) -> GeoTransform {
        self.geo.unwrap_or(IDENTITY)
    }

    /// RGBA of mosaic pixels `col..col+width` of row `row` into `out`
    /// (`4 * width` bytes); transparent outside the mosaic.
    fn sample_row(&self, col: i64, row: i64, width: usize, out: &mut [u8]) {
        out.fill(0);
        if row < 0 || row as usize >= self.height {
            return;
        }
        let row = row as usize;
        for p in &self.parts {
            let r = &p.raster;
            if row < p.row0 || row >= p.row0 + r.height {
                continue;
            }
            let pr = row - p.row0;
            let start = col.max(p.col0 as i64);
            let end = (col + width as i64).min((p.col0 + r.width) as i64);
            for c in start..end {
                let pc = (c as usize) - p.col0;
                let base = (pr * r.width + pc) * r.bands;
                let Some(px) = r.data.get(base..base + r.bands) else {
                    continue;
                };
                let rgba = to_rgba(px, r.nodata);
                if rgba[3] == 0 {
                    continue;
                }
                let o = ((c - col) as usize) * RGBA;
                if let Some(dst) = out.get_mut(o..o + RGBA) {
                    dst.copy_from_slice(&rgba);
                }
            }
        }
    }

    /// The RGBA block of `width` x `height` pixels whose top-left is mosaic
    /// pixel `(col, row)` (may lie partly or wholly outside: transparent
    /// there), row-major, 4 bytes per pixel.
    pub fn sample_window(
        &self,
        col: i64,
        row: i64,
        width: usize,
        height: usize,
    ) -> Result<Vec<u8>> {
        let n = width
            .checked_mul(height)
            .and_then(|n| n.checked_mul(RGBA))
            .ok_or_else(|| Error::params("map source: window size overflows"))?;
        let mut out = vec![0u8; n];
        if width == 0 {
            return Ok(out);
        }
        for (i, chunk) in out.chunks_mut(width * RGBA).enumerate() {
            self.sample_row(col, row + i as i64, width, chunk);
        }
        Ok(out)
    }
}

fn check_north_up(g: &GeoTransform, i: usize) -> Result<()> {
    let [_, a, b, _, c, d] = g.coeffs;
    if b != 0.0 || c != 0.0 || a == 0.0 || d == 0.0 || !a.is_finite() || !d.is_finite() {
        return Err(Error::params(format!(
            "map source: raster {i} transform {:?} is rotated or singular (north-up rasters only)",
            g.coeffs
        )));
    }
    Ok(())
}

fn to_rgba(px: &[u8], nodata: Option<f64>) -> [u8; 4] {
    let (rgb, alpha) = match px.len() {
        1 => ([px[0]; 3], OPAQUE),
        2 => ([px[0]; 3], px[1]),
        3 => ([px[0], px[1], px[2]], OPAQUE),
        _ if px.len() >= 4 && px.len() == 4 => ([px[0], px[1], px[2]], px[3]),
        _ => ([px[0], px[1], px[2]], OPAQUE),
    };
    let colour_bands = if px.len() <= 2 { &px[..1] } else { &px[..3] };
    if let Some(nd) = nodata
        && colour_bands.iter().all(|&v| f64::from(v) == nd)
    {
        return [0; 4];
    }
    [rgb[0], rgb[1], rgb[2], alpha]
}

// ---------------------------------------------------------------------------
// Resampling
// ---------------------------------------------------------------------------

/// Overlaps of output pixel `i` (covering source `[i*f + o, (i+1)*f + o)`)
/// with source pixels: `(source index, overlap length)`.
fn overlaps(i: usize, f: f64, o: f64) -> Vec<(i64, f64)> {
    let a = i as f64 * f + o;
    let b = a + f;
    let mut v = Vec::new();
    let mut s = a.floor() as i64;
    while (s as f64) < b {
        let lo = (s as f64).max(a);
        let hi = ((s + 1) as f64).min(b);
        if hi > lo {
            v.push((s, hi - lo));
        }
        s += 1;
    }
    v
}

/// Area-weighted resampling of the source region starting at `origin`
/// (source px) with `f` source px per output px per axis into an
/// `n x n` RGBA tile.
fn resample_box(map: &MapSource, origin: [f64; 2], f: [f64; 2], n: usize) -> Vec<u8> {
    let cols: Vec<Vec<(i64, f64)>> = (0..n).map(|i| overlaps(i, f[0], origin[0])).collect();
    let c_first = cols.first().and_then(|v| v.first()).map_or(0, |p| p.0);
    let c_last = cols.last().and_then(|v| v.last()).map_or(0, |p| p.0);
    let span = (c_last - c_first + 1).max(0) as usize;
    let mut row_buf = vec![0u8; span * RGBA];
    let mut out = vec![0u8; n * n * RGBA];
    // Accumulators per output column: sum w*a*rgb, sum w*a, sum w.
    let mut acc = vec![[0.0f64; 5]; n];
    for (oy, out_row) in out.chunks_mut(n * RGBA).enumerate() {
        for a in acc.iter_mut() {
            *a = [0.0; 5];
        }
        for (sr, wr) in overlaps(oy, f[1], origin[1]) {
            map.sample_row(c_first, sr, span, &mut row_buf);
            for (ox, col) in cols.iter().enumerate() {
                let a = &mut acc[ox];
                for &(sc, wc) in col {
                    let k = ((sc - c_first) as usize) * RGBA;
                    let Some(px) = row_buf.get(k..k + RGBA) else {
                        continue;
                    };
                    let w = wr * wc;
                    let wa = w * f64::from(px[3]);
                    a[0] += wa * f64::from(px[0]);
                    a[1] += wa * f64::from(px[1]);
                    a[2] += wa * f64::from(px[2]);
                    a[3] += wa;
                    a[4] += w;
                }
            }
        }
        for (ox, a) in acc.iter().enumerate() {
            let o = ox * RGBA;
            if a[3] > 0.0 && a[4] > 0.0 {
                for ch in 0..3 {
                    out_row[o + ch] = round_u8(a[ch] / a[3]);
                }
                out_row[o + 3] = round_u8(a[3] / a[4]);
            }
        }
    }
    out
}

fn round_u8(v: f64) -> u8 {
    (v + 0.5).floor().clamp(0.0, 255.0) as u8
}

/// Grey-level Shannon entropy in bits over opaque pixels (grey = (299 R +
/// 587 G + 114 B) / 1000, integer); 0 when no pixel is opaque.
pub fn grey_entropy(rgba: &[u8]) -> f64 {
    let mut hist = [0u64; 256];
    let mut n = 0u64;
    for px in rgba.chunks_exact(RGBA) {
        if px[3] == 0 {
            continue;
        }
        let g = (299 * u32::from(px[0]) + 587 * u32::from(px[1]) + 114 * u32::from(px[2])) / 1000;
        hist[g.min(255) as usize] += 1;
        n += 1;
    }
    if n == 0 {
        return 0.0;
    }
    let nf = n as f64;
    let mut h = 0.0;
    for &c in &hist {
        if c > 0 {
            let p = c as f64 / nf;
            h -= p * p.log2();
        }
    }
    h
}

fn encode_png(rgba: &[u8], n: u32, path: &Path) -> Result<Vec<u8>> {
    use image::ImageEncoder;
    let opaque = rgba.chunks_exact(RGBA).all(|p| p[3] == OPAQUE);
    let mut bytes = Vec::new();
    let enc = image::codecs::png::PngEncoder::new(&mut bytes);
    let res = if opaque {
        let rgb: Vec<u8> = rgba
            .chunks_exact(RGBA)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect();
        enc.write_image(&rgb, n, n, image::ExtendedColorType::Rgb8)
    } else {
        enc.write_image(rgba, n, n, image::ExtendedColorType::Rgba8)
    };
    res.map_err(|e| Error::Image {
        path: path.to_path_buf(),
        message: format!("PNG encoding failed: {e}"),
    })?;
    Ok(bytes)
}

/// One tile to render.
struct Job {
    record: TileRecord,
    render: Render,
}

enum Render {
    Box { origin: [f64; 2], f: [f64; 2] },
    Mercator { zoom: u32, x: u32, y: u32 },
}

/// Cut `map` into tiles under `out_dir` (created if missing) per `scheme`
/// and return the index of the written tiles (sorted by zoom, x, y).
///
/// Tiles are rendered in parallel (rayon) and written atomically; the
/// output is byte-identical for any thread count. Fully transparent tiles
/// are skipped when `params.skip_transparent`; tiles below
/// `params.min_entropy` go to [`TileIndex::filtered`].
///
/// Errors: bad parameters (tile size, zooms), a Web Mercator scheme on a
/// map whose CRS does not convert to lon/lat, and I/O failures.
pub fn cut_tiles(
    map: &MapSource,
    scheme: &TileScheme,
    params: &TileParams,
    out_dir: &Path,
) -> Result<TileIndex> {
    cut_tiles_part(map, scheme, params, out_dir, TilePart::WHOLE)
}

/// One part of the tiles of a scheme: tile number `j` of the scheme's
/// fixed order (zoom as listed, then x, then y) belongs to part
/// `j % count`, so `count` parts cut disjoint tiles and together cut all
/// of them. [`TileIndex::merge`] joins the parts' indices.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TilePart {
    /// This part, `0..count`.
    pub index: usize,
    /// Number of parts (at least 1).
    pub count: usize,
}

impl TilePart {
    /// Every tile.
    pub const WHOLE: TilePart = TilePart { index: 0, count: 1 };

    fn owns(&self, j: usize) -> bool {
        j % self.count == self.index
    }
}

/// [`cut_tiles`] for one [`TilePart`]: renders and writes only that part's
/// tiles and returns their index (the levels, georeference and loc frame
/// are those of the whole scheme).
pub fn cut_tiles_part(
    map: &MapSource,
    scheme: &TileScheme,
    params: &TileParams,
    out_dir: &Path,
    part: TilePart,
) -> Result<TileIndex> {
    if part.count == 0 || part.index >= part.count {
        return Err(Error::params(format!(
            "tiles: part {} of {} must satisfy 0 <= part < count",
            part.index, part.count
        )));
    }
    if params.tile_px == 0 || params.tile_px > MAX_TILE_PX {
        return Err(Error::params(format!(
            "tiles: tile_px {} must be in 1..={MAX_TILE_PX}",
            params.tile_px
        )));
    }
    let n = params.tile_px as usize;
    let tp = f64::from(params.tile_px);
    let geo = map.geo_or_identity();
    let (w, h) = (map.width(), map.height());
    let loc = match (params.loc, map.geo()) {
        (LocConvention::GtaUav, _) | (LocConvention::Auto, None) => LocTransform {
            origin: [0.0, 0.0],
            scale: [GTA_LOC_PER_PX, GTA_LOC_PER_PX],
        },
        (LocConvention::MapMetres, _) | (LocConvention::Auto, Some(_)) => {
            let tl = geo.pixel_to_map(0.0, 0.0);
            LocTransform {
                origin: tl,
                scale: [geo.coeffs[1].signum(), geo.coeffs[5].signum()],
            }
        }
    };
    let crs = map.crs();
    let mut levels = Vec::new();
    let mut jobs = Vec::new();
    match scheme {
        TileScheme::Gta { zooms } => {
            for &z in zooms {
                let level = gta_level(z, w, h)?;
                let f = level.tile_src_px[0] / tp;
                let (cols, rows) = kept_counts(&level, params.drop_last_row_col);
                for x in 0..cols {
                    for y in 0..rows {
                        let record = make_record(&level, &geo, &loc, crs, gta_name(z, x, y), x, y);
                        let origin = [
                            f64::from(x) * level.tile_src_px[0],
                            f64::from(y) * level.tile_src_px[1],
                        ];
                        if origin[0] >= w as f64 || origin[1] >= h as f64 {
                            continue; // entirely in the square padding
                        }
                        jobs.push(Job {
                            record,
                            render: Render::Box { origin, f: [f, f] },
                        });
                    }
                }
                levels.push(level);
            }
        }
        TileScheme::VisLoc { area } => {
            let max_dim = w.max(h) as f64;
            let max_zoom = (max_dim / tp).log2().ceil().max(0.0) as u32;
            for z in 0..=max_zoom {
                let scale = f64::from(1u32 << (max_zoom - z));
                let sw = (w as f64 / scale).ceil();
                let sh = (h as f64 / scale).ceil();
                let f = [w as f64 / sw, h as f64 / sh];
                let cols = (sw / tp).ceil() as u32;
                let rows = (sh / tp).ceil() as u32;
                let level = TileLevel {
                    zoom: z,
                    tile_src_px: [tp * f[0], tp * f[1]],
                    cols,
                    rows,
                };
                let (kc, kr) = kept_counts(&level, params.drop_last_row_col);
                for x in 0..kc {
                    for y in 0..kr {
                        let record =
                            make_record(&level, &geo, &loc, crs, visloc_name(area, z, x, y), x, y);
                        let origin = [
                            f64::from(x) * level.tile_src_px[0],
                            f64::from(y) * level.tile_src_px[1],
                        ];
                        jobs.push(Job {
                            record,
                            render: Render::Box { origin, f },
                        });
                    }
                }
                levels.push(level);
            }
        }
        TileScheme::WebMercator { zooms } => {
            let g = crs.and_then(geographic).ok_or_else(|| {
                Error::params(format!(
                    "tiles: Web Mercator tiles need a map CRS convertible to lon/lat (UTM EPSG 326xx/327xx or EPSG:4326); this map has {}",
                    skyloc_core::crs::label(crs)
                ))
            })?;
            let crs_v = crs.cloned();
            for &z in zooms {
                if z > MAX_ZOOM {
                    return Err(Error::params(format!("tiles: zoom {z} above {MAX_ZOOM}")));
                }
                let corners = [
                    geo.pixel_to_map(0.0, 0.0),
                    geo.pixel_to_map(w as f64, 0.0),
                    geo.pixel_to_map(0.0, h as f64),
                    geo.pixel_to_map(w as f64, h as f64),
                ];
                let mut tmin = [u32::MAX; 2];
                let mut tmax = [0u32; 2];
                for c in corners {
                    let Some(ll) = crs_v.as_ref().and_then(|c2| map_to_lon_lat(c2, c)) else {
                        continue;
                    };
                    let t = webmerc::lon_lat_to_tile(ll[0], ll[1], z as u8)?;
                    tmin = [tmin[0].min(t.x()), tmin[1].min(t.y())];
                    tmax = [tmax[0].max(t.x()), tmax[1].max(t.y())];
                }
                for x in tmin[0]..=tmax[0] {
                    for y in tmin[1]..=tmax[1] {
                        let b = webmerc::tile_bounds(z as u8, x, y)?;
                        let pts = [
                            lon_lat_to_map(g, b.west, b.north),
                            lon_lat_to_map(g, b.east, b.north),
                            lon_lat_to_map(g, b.east, b.south),
                            lon_lat_to_map(g, b.west, b.south),
                        ];
                        let (bounds, corners) = outline(pts);
                        let cll = [(b.west + b.east) / 2.0, (b.north + b.south) / 2.0];
                        let center = lon_lat_to_map(g, cll[0], cll[1]);
                        jobs.push(Job {
                            record: TileRecord {
                                name: format!("{z}/{x}/{y}.png"),
                                zoom: z,
                                x,
                                y,
                                center_loc: loc.loc_from_map(center),
                                center_lon_lat: Some(cll),
                                bounds,
                                corners,
                                axis_aligned: false,
                                entropy: None,
                            },
                            render: Render::Mercator { zoom: z, x, y },
                        });
                    }
                }
            }
        }
    }
    if params.write {
        std::fs::create_dir_all(out_dir).map_err(|e| skyloc_core::Error::io(out_dir, e))?;
    }
    let merc = match scheme {
        TileScheme::WebMercator { .. } => crs.and_then(geographic),
        _ => None,
    };
    let jobs: Vec<Job> = jobs
        .into_iter()
        .enumerate()
        .filter(|(j, _)| part.owns(*j))
        .map(|(_, job)| job)
        .collect();
    let results: Vec<Result<Option<(bool, TileRecord)>>> = jobs
        .into_par_iter()
        .map(|job| {
            let rgba = match job.render {
                Render::Box { origin, f } => resample_box(map, origin, f, n),
                Render::Mercator { zoom, x, y } => {
                    let Some(g) = merc else {
                        return Err(Error::params("tiles: no geographic CRS"));
                    };
                    render_mercator(map, &geo, g, zoom, x, y, n)?
                }
            };
            if params.skip_transparent && rgba.chunks_exact(RGBA).all(|p| p[3] == 0) {
                return Ok(None);
            }
            let mut record = job.record;
            if let Some(min_e) = params.min_entropy {
                let e = grey_entropy(&rgba);
                record.entropy = Some(e);
                if e < min_e {
                    return Ok(Some((false, record)));
                }
            }
            if params.write {
                let path = out_dir.join(&record.name);
                if let Some(parent) = path.parent() {
                    std::fs::create_dir_all(parent)
                        .map_err(|e| skyloc_core::Error::io(parent, e))?;
                }
                let bytes = encode_png(&rgba, params.tile_px, &path)?;
                skyloc_core::fsutil::write_bytes_atomic(&path, &bytes)?;
            }
            Ok(Some((true, record)))
        })
        .collect();
    let mut tiles = Vec::new();
    let mut filtered = Vec::new();
    for r in results {
        match r? {
            Some((true, rec)) => tiles.push(rec),
            Some((false, rec)) => filtered.push(rec),
            None => {}
        }
    }
    Ok(TileIndex::new(
        scheme.clone(),
        [w, h],
        geo,
        crs.cloned(),
        loc,
        levels,
        tiles,
        filtered,
    ))
}

/// A Web Mercator tile: a fixed `k x k` grid of nearest samples per output
/// pixel, averaged (alpha-weighted), `k` from the source resolution.
fn render_mercator(
    map: &MapSource,
    geo: &GeoTransform,
    g: Geographic,
    zoom: u32,
    x: u32,
    y: u32,
    n: usize,
) -> Result<Vec<u8>> {
    let mb = webmerc::tile_to_mercator_bounds(zoom as u8, x, y)?;
    let (mx0, my1) = (mb.min_x, mb.max_y);
    let step = (mb.max_x - mb.min_x) / n as f64;
    // Source pixels per output pixel, roughly (ground size / pixel size).
    let c =
        webmerc::web_mercator_to_lon_lat((mb.min_x + mb.max_x) / 2.0, (mb.min_y + mb.max_y) / 2.0);
    let ground = step * c[1].to_radians().cos();
    let px = geo.pixel_size()[0].max(f64::MIN_POSITIVE);
    let px_m = match g {
        Geographic::LonLat => px * 111_320.0,
        Geographic::Utm(_) => px,
    };
    let k = ((ground / px_m).ceil() as usize).clamp(1, MAX_SUPERSAMPLE);
    let mut out = vec![0u8; n * n * RGBA];
    let (w, h) = (map.width() as i64, map.height() as i64);
    let mut buf = [0u8; RGBA];
    for oy in 0..n {
        for ox in 0..n {
            let mut a = [0.0f64; 5];
            for sy in 0..k {
                for sx in 0..k {
                    let mx = mx0 + (ox as f64 + (sx as f64 + 0.5) / k as f64) * step;
                    let my = my1 - (oy as f64 + (sy as f64 + 0.5) / k as f64) * step;
                    let ll = webmerc::web_mercator_to_lon_lat(mx, my);
                    let p = lon_lat_to_map(g, ll[0], ll[1]);
                    let Some(pp) = geo.map_to_pixel(p[0], p[1]) else {
                        continue;
                    };
                    let (c, r) = (pp[0].floor() as i64, pp[1].floor() as i64);
                    a[4] += 1.0;
                    if c < 0 || r < 0 || c >= w || r >= h {
                        continue;
                    }
                    map.sample_row(c, r, 1, &mut buf);
                    let wa = f64::from(buf[3]);
                    for ch in 0..3 {
                        a[ch] += wa * f64::from(buf[ch]);
                    }
                    a[3] += wa;
                }
            }
            let o = (oy * n + ox) * RGBA;
            if a[3] > 0.0 && a[4] > 0.0 {
                for ch in 0..3 {
                    out[o + ch] = round_u8(a[ch] / a[3]);
                }
                out[o + 3] = round_u8(a[3] / a[4]);
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use skyloc_core::testing::shared_data;

    fn checker(w: usize, h: usize) -> Raster<u8> {
        let mut data = Vec::with_capacity(w * h * 3);
        for r in 0..h {
            for c in 0..w {
                let v = if (c / 4 + r / 4) % 2 == 0 { 200 } else { 20 };
                data.extend_from_slice(&[v, (c % 256) as u8, (r % 256) as u8]);
            }
        }
        Raster::new(w, h, 3, data).unwrap()
    }

    #[test]
    fn overlaps_cover_exactly() {
        let v = overlaps(1, 1.5, 0.0);
        assert_eq!(v, vec![(1, 0.5), (2, 1.0)]);
        let v = overlaps(0, 0.75, 0.0);
        assert_eq!(v, vec![(0, 0.75)]);
        let sum: f64 = overlaps(3, 6.0, 0.0).iter().map(|p| p.1).sum();
        assert_eq!(sum, 6.0);
    }

    #[test]
    fn gta_layout_geometry_and_names() {
        let idx = TileIndex::gta_layout(24576, &[4, 7], false).unwrap();
        assert_eq!(idx.tiles.len(), 256 + 16384);
        let t = &idx.tiles[idx.find(4, 2, 3).unwrap()];
        assert_eq!(t.name, "4_0_2_3.png");
        assert_eq!(t.bounds, [[3072.0, 4608.0], [4608.0, 6144.0]]);
        // 0.45 * 1536 * (2.5, 3.5)
        assert!((t.center_loc[0] - 0.45 * 1536.0 * 2.5).abs() < 1e-9);
        assert!((t.center_loc[1] - 0.45 * 1536.0 * 3.5).abs() < 1e-9);
        let t7 = &idx.tiles[idx.find(7, 0, 0).unwrap()];
        assert!((t7.bounds[1][0] - 192.0).abs() < 1e-12);
        let d = TileIndex::gta_layout(24576, &[4], true).unwrap();
        assert_eq!(d.tiles.len(), 225);
        assert!(d.find(4, 15, 0).is_none());
        assert!(TileIndex::gta_layout(100, &[40], false).is_err());
    }

    #[test]
    fn gta_cut_box_average_and_padding() {
        // 8 x 4 map, tile 2 px, zoom 1: canvas 8 x 8 -> 4 x 4 px; tiles 2x2.
        let mut r = checker(8, 4);
        for v in r.data.iter_mut() {
            *v = 100;
        }
        // top-left 2x2 block brighter in red: average of 4 px of 200,100,100,100 = 125
        r.data[0] = 200;
        let dir = tempfile::tempdir().unwrap();
        let map = MapSource::from_raster(r).unwrap();
        let params = TileParams {
            tile_px: 2,
            ..Default::default()
        };
        let idx = cut_tiles(
            &map,
            &TileScheme::Gta { zooms: vec![1] },
            &params,
            dir.path(),
        )
        .unwrap();
        // The bottom row of tiles is in the padding: not written.
        let names: Vec<_> = idx.tiles.iter().map(|t| t.name.clone()).collect();
        assert_eq!(names, vec!["1_0_0_0.png", "1_0_1_0.png"]);
        let img = image::open(dir.path().join("1_0_0_0.png"))
            .unwrap()
            .to_rgba8();
        assert_eq!(img.get_pixel(0, 0).0, [125, 100, 100, 255]);
        assert_eq!(img.get_pixel(1, 1).0, [100, 100, 100, 255]);
        // Loc: 0.45 * 4 * (0.5, 0.5)
        assert!((idx.tiles[0].center_loc[0] - 0.9).abs() < 1e-12);
    }

    #[test]
    fn deterministic_across_threads_and_entropy_filter() {
        let map = MapSource::from_raster(checker(40, 30)).unwrap();
        let params = TileParams {
            tile_px: 8,
            min_entropy: Some(0.5),
            ..Default::default()
        };
        let run = |threads: usize| {
            let dir = tempfile::tempdir().unwrap();
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let idx = pool
                .install(|| {
                    cut_tiles(
                        &map,
                        &TileScheme::VisLoc { area: "01".into() },
                        &params,
                        dir.path(),
                    )
                })
                .unwrap();
            let files: Vec<Vec<u8>> = idx
                .tiles
                .iter()
                .map(|t| std::fs::read(dir.path().join(&t.name)).unwrap())
                .collect();
            (idx, files)
        };
        let (a, fa) = run(1);
        let (b, fb) = run(2);
        assert_eq!(a, b);
        assert_eq!(fa, fb);
        // max_zoom = ceil(log2(40/8)) = 3; z=3 full res: 5 x 4 tiles.
        let l3 = a.level(3).unwrap();
        assert_eq!((l3.cols, l3.rows), (5, 4));
        assert!(a.tiles.iter().any(|t| t.name == "01_3_004_003.png"));
        // Level 0 is 5 x 4 px of an 8 px tile: one tile.
        assert_eq!(a.level(0).unwrap().cols, 1);
        assert!(a.tiles.iter().all(|t| t.entropy.unwrap() >= 0.5));
    }

    #[test]
    fn parts_cut_disjoint_tiles_and_merge_to_the_whole() {
        let map = MapSource::from_raster(checker(40, 30)).unwrap();
        let params = TileParams {
            tile_px: 8,
            min_entropy: Some(0.5),
            write: false,
            ..Default::default()
        };
        let scheme = TileScheme::VisLoc { area: "01".into() };
        let nowhere = Path::new("/nonexistent");
        let whole = cut_tiles(&map, &scheme, &params, nowhere).unwrap();
        let parts: Vec<TileIndex> = (0..3)
            .map(|index| {
                cut_tiles_part(
                    &map,
                    &scheme,
                    &params,
                    nowhere,
                    TilePart { index, count: 3 },
                )
                .unwrap()
            })
            .collect();
        let sizes: Vec<usize> = parts.iter().map(|p| p.tiles.len()).collect();
        assert!(sizes.iter().all(|&n| n > 0), "{sizes:?}");
        assert_eq!(sizes.iter().sum::<usize>(), whole.tiles.len());
        // In any order.
        let mut shuffled = parts.clone();
        shuffled.reverse();
        assert_eq!(TileIndex::merge(shuffled).unwrap(), whole);
        // The same part twice, parts of another cut, no part: errors.
        let twice = vec![parts[0].clone(), parts[0].clone()];
        let e = TileIndex::merge(twice).unwrap_err().to_string();
        assert!(e.contains("two parts"), "{e}");
        let other = cut_tiles(&map, &TileScheme::Gta { zooms: vec![1] }, &params, nowhere).unwrap();
        let e = TileIndex::merge(vec![parts[0].clone(), other])
            .unwrap_err()
            .to_string();
        assert!(e.contains("another map or scheme"), "{e}");
        assert!(TileIndex::merge(Vec::new()).is_err());
        let bad = TilePart { index: 3, count: 3 };
        assert!(cut_tiles_part(&map, &scheme, &params, nowhere, bad).is_err());
    }

    #[test]
    fn entropy_by_hand() {
        let flat = [10u8, 10, 10, 255].repeat(16);
        assert_eq!(grey_entropy(&flat), 0.0);
        let mut two = [0u8, 0, 0, 255].repeat(8);
        two.extend([255u8, 255, 255, 255].repeat(8));
        assert!((grey_entropy(&two) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn uniform_tile_filtered() {
        let r = Raster::new(16, 16, 3, vec![77u8; 16 * 16 * 3]).unwrap();
        let map = MapSource::from_raster(r).unwrap();
        let params = TileParams {
            tile_px: 8,
            min_entropy: Some(0.1),
            write: false,
            ..Default::default()
        };
        let idx = cut_tiles(
            &map,
            &TileScheme::Gta { zooms: vec![1] },
            &params,
            Path::new("/nonexistent"),
        )
        .unwrap();
        assert!(idx.tiles.is_empty());
        assert_eq!(idx.filtered.len(), 4);
    }

    #[test]
    fn a_mosaic_of_two_crss_names_both_in_words() {
        let raster = |x0: f64, crs: Option<Crs>| {
            let mut r = Raster::new(4, 4, 3, vec![0u8; 48]).unwrap();
            r.geo = Some(GeoTransform::north_up(x0, 100.0, 1.0, 1.0));
            r.crs = crs;
            r
        };
        let e = MapSource::from_rasters(vec![
            raster(0.0, Some(Crs::from_epsg(32615))),
            raster(4.0, None),
        ])
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("raster 1 CRS no CRS differs from raster 0 (EPSG:32615)"),
            "{e}"
        );
        assert!(!e.contains("Some(") && !e.contains("Crs {"), "{e}");
    }

    #[test]
    fn mosaic_of_quadrants_equals_whole() {
        let Some(whole) = shared_data("rasterio/RGB.byte.tif") else {
            return;
        };
        let whole = skyloc_io::raster::read_u8(whole).unwrap();
        let mut parts = Vec::new();
        for i in 1..=4 {
            let Some(p) = shared_data(&format!("rasterio/rgb{i}.tif")) else {
                return;
            };
            parts.push(skyloc_io::raster::read_u8(p).unwrap());
        }
        let m = MapSource::from_rasters(parts).unwrap();
        let w = MapSource::from_raster(whole).unwrap();
        assert_eq!((m.width(), m.height()), (w.width(), w.height()));
        let ga = m.geo().unwrap();
        let gb = w.geo().unwrap();
        for k in 0..6 {
            assert!((ga.coeffs[k] - gb.coeffs[k]).abs() < 1e-6);
        }
        let a = m.sample_window(-3, 100, 200, 50).unwrap();
        let b = w.sample_window(-3, 100, 200, 50).unwrap();
        assert_eq!(a, b);
        // A web mercator tile at z 8 covering the map exists.
        let params = TileParams {
            write: false,
            tile_px: 16,
            ..Default::default()
        };
        let idx = cut_tiles(
            &m,
            &TileScheme::WebMercator { zooms: vec![7] },
            &params,
            Path::new("/nonexistent"),
        )
        .unwrap();
        assert!(!idx.tiles.is_empty());
        // No regular levels: the GTA window is refused, the spatial index
        // works on the (non axis-aligned) tile quads.
        let t0 = &idx.tiles[0];
        let c = [
            (t0.bounds[0][0] + t0.bounds[1][0]) / 2.0,
            (t0.bounds[0][1] + t0.bounds[1][1]) / 2.0,
        ];
        let fp = skyloc_core::polygon::Polygon::new(t0.corners.to_vec());
        let win = crate::pairing::PairParams {
            candidates: crate::pairing::Candidates::GtaWindow { radius: 6 },
            ..Default::default()
        };
        assert!(crate::pairing::pair_frame(&fp, c, &idx, &win).is_err());
        let p = crate::pairing::pair_frame(&fp, c, &idx, &Default::default()).unwrap();
        assert_eq!(p.positives.len(), 1);
        assert!((p.positives[0].iou - 1.0).abs() < 1e-9);
        for t in &idx.tiles {
            let ll = t.center_lon_lat.unwrap();
            assert!(
                ll[0] > -82.0 && ll[0] < -73.0 && ll[1] > 20.0 && ll[1] < 28.0,
                "{ll:?}"
            );
        }
    }

    #[test]
    fn cut_index_matches_layout_and_drops_last() {
        let map = MapSource::from_raster(checker(64, 64)).unwrap();
        let params = TileParams {
            tile_px: 8,
            write: false,
            ..TileParams::gta_uav()
        };
        let idx = cut_tiles(
            &map,
            &TileScheme::Gta { zooms: vec![1, 2] },
            &params,
            Path::new("/x"),
        )
        .unwrap();
        let layout = TileIndex::gta_layout(64, &[1, 2], true).unwrap();
        assert_eq!(idx.tiles, layout.tiles);
        assert_eq!(idx.tiles.len(), 1 + 9);
        assert!(idx.find(2, 3, 0).is_none() && idx.find(2, 2, 2).is_some());
        // Loc: 0.45 * 16 * (2.5, 2.5) for tile 2_0_2_2.
        let t = &idx.tiles[idx.find(2, 2, 2).unwrap()];
        assert!((t.center_loc[0] - 0.45 * 16.0 * 2.5).abs() < 1e-12);
    }

    #[test]
    fn georeferenced_loc_is_metres_south() {
        let mut r = checker(32, 32);
        r.geo = Some(GeoTransform::north_up(1000.0, 5000.0, 2.0, 2.0));
        let map = MapSource::from_raster(r).unwrap();
        let params = TileParams {
            tile_px: 16,
            write: false,
            ..Default::default()
        };
        let idx = cut_tiles(
            &map,
            &TileScheme::Gta { zooms: vec![1] },
            &params,
            Path::new("/x"),
        )
        .unwrap();
        let t = &idx.tiles[idx.find(1, 1, 0).unwrap()];
        // Tile (1, 0): pixels 16..32 x 0..16 -> map x 1032..1064, y 4968..5000.
        assert_eq!(t.bounds, [[1032.0, 4968.0], [1064.0, 5000.0]]);
        assert_eq!(t.center_loc, [48.0, 16.0]);
        assert_eq!(idx.loc.map_from_loc([48.0, 16.0]), [1048.0, 4984.0]);
    }

    #[test]
    fn utm_wkt_fallback() {
        let wkt = r#"PROJCS["UTM Zone 18, Northern Hemisphere",GEOGCS["x",DATUM["unknown",SPHEROID["WGS 84",6378137,298.257223563]]],PROJECTION["Transverse_Mercator"],PARAMETER["latitude_of_origin",0],PARAMETER["central_meridian",-75],PARAMETER["scale_factor",0.9996],PARAMETER["false_easting",500000],PARAMETER["false_northing",0],UNIT["metre",1]]"#;
        assert_eq!(utm_from_wkt(wkt), Some((18, true)));
        assert_eq!(
            utm_from_wkt(&wkt.replace("\"false_northing\",0", "\"false_northing\",10000000")),
            Some((18, false))
        );
        assert_eq!(utm_from_wkt(&wkt.replace("-75", "-74")), None);
    }

    #[test]
    fn bad_inputs() {
        assert!(MapSource::from_rasters(vec![]).is_err());
        let a = checker(4, 4);
        let b = checker(4, 4);
        assert!(MapSource::from_rasters(vec![a.clone(), b]).is_err()); // no georef
        let map = MapSource::from_raster(a).unwrap();
        let err = cut_tiles(
            &map,
            &TileScheme::WebMercator { zooms: vec![3] },
            &TileParams::default(),
            Path::new("/x"),
        );
        assert!(err.is_err());
        let p = TileParams {
            tile_px: 0,
            ..Default::default()
        };
        assert!(
            cut_tiles(
                &map,
                &TileScheme::Gta { zooms: vec![0] },
                &p,
                Path::new("/x")
            )
            .is_err()
        );
    }
}

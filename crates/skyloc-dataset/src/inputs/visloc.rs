//! UAV-VisLoc flights to a [`Flight`].
//!
//! UAV-VisLoc (IntelliSensing, 2024) ships one folder per flight area:
//!
//! ```text
//! UAV-VisLoc/
//!   satellite_coordinates_range.csv   mapname,LT_lat_map,LT_lon_map,RB_lat_map,RB_lon_map,region
//!   03/
//!     03.csv                          num,filename,date,lat,lon,height,Omega,Kappa,Phi1,Phi2
//!     drone/03_0001.JPG ...
//!     satellite03.tif                 the satellite map of the area (lat/lon degrees)
//! ```
//!
//! Per the dataset's readme, `lat, lon` is the centre of the drone image,
//! `height` the flight height, `Omega` the pitch, `Kappa` the roll, and
//! `Phi1`, `Phi2` two estimates of the yaw (Phi1 has the higher
//! confidence). The Game4Loc preprocessing reads `Phi1` (the second-to-last
//! column) as the heading, clockwise from north, and models a nadir camera
//! whose footprint is a heading-aligned rectangle (spec-dataset §2).
//!
//! ## Frames
//!
//! * World frame: the **UTM zone of the satellite map's centre** (WGS 84,
//!   EPSG 326zz/327zz): x easting, y northing, z = the CSV `height` in
//!   metres. There is no DSM, so the ground is the plane z = 0 and
//!   `height_above_ground` is the CSV height (as the reference footprint
//!   uses it).
//! * Camera centre: `(lat, lon)` projected to that zone, z = height.
//! * Rotation: a nadir camera whose image top points along the heading:
//!   [`EulerConvention::YawPitchRoll`]
//!   `{yaw: heading, pitch: -90, roll: 0}` (true north), turned into grid
//!   axes by the grid convergence γ at the camera (`R_cam←utm =
//!   R_cam←enu · Rz(−γ)`). Omega/Kappa are not used (heading-only, as the
//!   reference).
//! * Camera: pinhole from the field of view ([`VisLocParams::hfov_deg`]
//!   across the heading = image width, [`VisLocParams::vfov_deg`] along it
//!   = image height; default 48.44 x 33.48 deg, the reference's "33.48 x
//!   48.44": its half extents are `h tan(33.48/2)` along the heading and
//!   `h tan(48.44/2)` across) at each image's real pixel size.
//!
//! ## Map
//!
//! The satellite image is in **EPSG:4326** (lon/lat degrees), not in the
//! flight's UTM frame: [`Flight::map`]`.ortho` names it (absolute path) and
//! `map.ortho_georef` carries its georeference (EPSG:4326 and the
//! geotransform; also the [`VisLocMap`] returned by [`VisLocFlight::read`],
//! and recorded in [`Flight::generator`] as `map_crs`,
//! `map_geotransform`). The dataset builder keeps the tiles in EPSG:4326 and
//! converts each UTM footprint into it before pairing. The geotransform comes from the GeoTIFF tags when
//! the file has them, else from the range CSV corners:
//! `x0 = LT_lon, dx = (RB_lon − LT_lon)/W, y0 = LT_lat, dy = −(LT_lat −
//! RB_lat)/H` (the corners are the outer corners of the corner pixels, as
//! the reference's `geo_to_image_coords` uses them). A builder converts
//! world positions to map pixels with [`VisLocMap::world_to_pixel`]
//! (UTM → lon/lat → pixel), or uses lat/lon directly as the reference does.

use crate::error::Warning;
use crate::{Error, Result};
use skyloc_core::camera::Intrinsics;
use skyloc_core::crs::Crs;
use skyloc_core::geodesy::{UtmZone, lon_lat_to_utm_zone, utm_to_lon_lat};
use skyloc_core::pose::{EulerConvention, Mat3, Pose, Quat};
use skyloc_core::raster::GeoTransform;
use skyloc_io::flight::{Flight, FlightCamera, FlightFrame, PoseRecord};
use skyloc_io::raster::read_info;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Default field of view across the heading (image width), degrees.
pub const VISLOC_HFOV_DEG: f64 = 48.44;
/// Default field of view along the heading (image height), degrees.
pub const VISLOC_VFOV_DEG: f64 = 33.48;
/// EPSG code of the satellite maps' CRS (WGS 84 lon/lat).
pub const VISLOC_MAP_EPSG: u32 = 4326;
/// Name of the coordinate-range CSV.
pub const RANGE_CSV: &str = "satellite_coordinates_range.csv";
/// Name of the generator recorded in [`Flight::generator`].
const GENERATOR: &str = "skyloc-dataset inputs::visloc";
/// Nadir pitch of the DJI convention, degrees.
const NADIR_PITCH_DEG: f64 = -90.0;
/// Largest accepted disagreement between the GeoTIFF georeference and the
/// range CSV corners, in map pixels, before a warning.
const CORNER_TOLERANCE_PX: f64 = 1.0;
/// Columns the flight CSV must have (the heading column is added).
const REQUIRED_COLUMNS: [&str; 4] = ["filename", "lat", "lon", "height"];
/// Columns of the range CSV.
const RANGE_COLUMNS: [&str; 5] = [
    "mapname",
    "LT_lat_map",
    "LT_lon_map",
    "RB_lat_map",
    "RB_lon_map",
];

/// Which CSV column gives the heading.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum VisLocHeading {
    /// `Phi1`, the higher-confidence yaw (what Game4Loc uses).
    #[default]
    Phi1,
    /// `Phi2`.
    Phi2,
}

impl VisLocHeading {
    fn column(self) -> &'static str {
        match self {
            Self::Phi1 => "Phi1",
            Self::Phi2 => "Phi2",
        }
    }
}

/// Options of [`VisLocFlight::open`].
#[derive(Debug, Clone, PartialEq)]
pub struct VisLocParams {
    /// Field of view across the heading (image width), degrees.
    pub hfov_deg: f64,
    /// Field of view along the heading (image height), degrees.
    pub vfov_deg: f64,
    /// The heading column.
    pub heading: VisLocHeading,
    /// Image size `[width, height]` to assume instead of reading each
    /// image's header (also allows frames whose image file is absent).
    pub image_size: Option<[u32; 2]>,
    /// The range CSV; when `None`, `satellite_coordinates_range.csv` is
    /// looked for in the flight folder, then in its parent.
    pub range_csv: Option<PathBuf>,
    /// The flight name; the folder name when `None`.
    pub name: Option<String>,
}

impl Default for VisLocParams {
    fn default() -> Self {
        Self {
            hfov_deg: VISLOC_HFOV_DEG,
            vfov_deg: VISLOC_VFOV_DEG,
            heading: VisLocHeading::Phi1,
            image_size: None,
            range_csv: None,
            name: None,
        }
    }
}

impl VisLocParams {
    fn validate(&self) -> Result<()> {
        for (name, v) in [("hfov_deg", self.hfov_deg), ("vfov_deg", self.vfov_deg)] {
            if !(v > 0.0 && v < 180.0) {
                return Err(Error::params(format!("{name} = {v} must be in (0, 180)")));
            }
        }
        if let Some([w, h]) = self.image_size
            && (w == 0 || h == 0)
        {
            return Err(Error::params(format!(
                "image_size {w} x {h} must be positive"
            )));
        }
        Ok(())
    }
}

/// Where a [`VisLocMap`]'s georeference came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GeorefSource {
    /// The GeoTIFF's own tags.
    GeoTiff,
    /// The corners in `satellite_coordinates_range.csv`.
    RangeCsv,
}

/// The satellite map of a flight area and its EPSG:4326 georeference.
#[derive(Debug, Clone, PartialEq)]
pub struct VisLocMap {
    /// The satellite image (absolute path).
    pub path: PathBuf,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Pixel (corner convention) to (lon, lat) degrees.
    pub geo: GeoTransform,
    /// Where `geo` came from.
    pub source: GeorefSource,
    /// The range CSV corners `[LT_lat, LT_lon, RB_lat, RB_lon]`, when the
    /// CSV lists the map.
    pub corners: Option<[f64; 4]>,
    /// The UTM zone of the map's centre: the flight's world frame.
    pub zone: UtmZone,
}

impl VisLocMap {
    /// The CRS of the map ([`VISLOC_MAP_EPSG`]).
    pub fn crs(&self) -> Crs {
        Crs::from_epsg(VISLOC_MAP_EPSG)
    }

    /// Map pixel coordinates (corner convention) of a world position (UTM
    /// easting, northing of [`zone`](Self::zone)).
    pub fn world_to_pixel(&self, easting: f64, northing: f64) -> Option<[f64; 2]> {
        let g = utm_to_lon_lat(easting, northing, self.zone);
        self.geo.map_to_pixel(g.lon, g.lat)
    }

    /// World position (UTM easting, northing) of map pixel coordinates.
    pub fn pixel_to_world(&self, col: f64, row: f64) -> [f64; 2] {
        let [lon, lat] = self.geo.pixel_to_map(col, row);
        let p = lon_lat_to_utm_zone(lon, lat, self.zone);
        [p.easting, p.northing]
    }
}

/// One parsed row of the flight CSV.
#[derive(Debug, Clone, PartialEq)]
pub struct VisLocRecord {
    /// 1-based line number in the CSV.
    pub line: usize,
    /// `num`, when present.
    pub num: Option<i64>,
    /// `filename`.
    pub filename: String,
    /// `date` as written.
    pub date: Option<String>,
    /// Latitude, degrees.
    pub lat: f64,
    /// Longitude, degrees.
    pub lon: f64,
    /// Flight height, metres.
    pub height: f64,
    /// `Omega` (pitch), degrees, when present.
    pub omega: Option<f64>,
    /// `Kappa` (roll), degrees, when present.
    pub kappa: Option<f64>,
    /// The heading column, degrees clockwise from north.
    pub heading: f64,
}

/// A converted UAV-VisLoc flight.
#[derive(Debug, Clone, PartialEq)]
pub struct VisLocFlight {
    /// The flight (world frame: UTM zone of the map).
    pub flight: Flight,
    /// The satellite map and its EPSG:4326 georeference.
    pub map: VisLocMap,
    /// Per-frame problems (skipped rows and frames).
    pub warnings: Vec<Warning>,
}

fn warn(frame: &str, message: String) -> Warning {
    Warning {
        frame: frame.to_string(),
        stage: "input".into(),
        message,
    }
}

/// Splits a CSV line on commas, trimming blanks and surrounding quotes
/// (UAV-VisLoc files have no quoted commas).
fn split_csv(line: &str) -> Vec<String> {
    line.split(',')
        .map(|f| f.trim().trim_matches('"').trim().to_string())
        .collect()
}

/// The header's column indices by (case-insensitive) name.
fn header_index(header: &str) -> BTreeMap<String, usize> {
    let header = header.trim_start_matches('\u{feff}');
    split_csv(header)
        .into_iter()
        .enumerate()
        .map(|(i, n)| (n.to_lowercase(), i))
        .collect()
}

fn column(index: &BTreeMap<String, usize>, path: &Path, name: &str) -> Result<usize> {
    index.get(&name.to_lowercase()).copied().ok_or_else(|| {
        Error::input(
            path,
            format!(
                "no column {name:?} in the header (found {:?})",
                index.keys().collect::<Vec<_>>()
            ),
        )
    })
}

/// Parses a flight CSV (`num,filename,date,lat,lon,height,Omega,Kappa,
/// Phi1,Phi2`; columns found by name, any order). A missing required column
/// (`filename, lat, lon, height` and the heading column) is an
/// [`Error::Input`] naming the file and the column; a bad row (too few
/// fields, a number that does not parse or is not finite, latitude beyond
/// ±90) is a [`Warning`] naming the file and line, and is skipped.
pub fn read_flight_csv(
    path: &Path,
    heading: VisLocHeading,
) -> Result<(Vec<VisLocRecord>, Vec<Warning>)> {
    let text = skyloc_core::fsutil::read_text(path)?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Err(Error::input(path, "empty CSV (no header)"));
    };
    let index = header_index(header);
    let mut cols = Vec::new();
    for name in REQUIRED_COLUMNS.iter().copied().chain([heading.column()]) {
        cols.push(column(&index, path, name)?);
    }
    let [c_file, c_lat, c_lon, c_height, c_heading] = [cols[0], cols[1], cols[2], cols[3], cols[4]];
    let optional = |n: &str| index.get(&n.to_lowercase()).copied();
    let (c_num, c_date, c_omega, c_kappa) = (
        optional("num"),
        optional("date"),
        optional("Omega"),
        optional("Kappa"),
    );
    let mut out = Vec::new();
    let mut warnings = Vec::new();
    for (i, line) in lines {
        let line_no = i + 1;
        let fields = split_csv(line);
        let at = |c: usize| fields.get(c).map(String::as_str).filter(|s| !s.is_empty());
        let label = at(c_file).unwrap_or("").to_string();
        let bad = |m: String| {
            warn(
                &label,
                format!("{}:{line_no}: {m}; row skipped", path.display()),
            )
        };
        let Some(filename) = at(c_file) else {
            warnings.push(bad("no filename".into()));
            continue;
        };
        let num = |c: usize, name: &str| -> std::result::Result<f64, String> {
            let s = at(c).ok_or_else(|| format!("no {name}"))?;
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("{name} {s:?} is not a finite number"))
        };
        let parsed = (|| -> std::result::Result<VisLocRecord, String> {
            let lat = num(c_lat, "lat")?;
            let lon = num(c_lon, "lon")?;
            if lat.abs() > 90.0 || lon.abs() > 360.0 {
                return Err(format!("lat {lat}, lon {lon} out of range"));
            }
            Ok(VisLocRecord {
                line: line_no,
                num: c_num.and_then(at).and_then(|s| s.parse().ok()),
                filename: filename.to_string(),
                date: c_date.and_then(at).map(str::to_string),
                lat,
                lon,
                height: num(c_height, "height")?,
                omega: c_omega.and_then(|c| num(c, "Omega").ok()),
                kappa: c_kappa.and_then(|c| num(c, "Kappa").ok()),
                heading: num(c_heading, heading.column())?,
            })
        })();
        match parsed {
            Ok(r) => out.push(r),
            Err(m) => warnings.push(bad(m)),
        }
    }
    Ok((out, warnings))
}

/// Map name → `[LT_lat, LT_lon, RB_lat, RB_lon]` (degrees).
pub type MapRanges = BTreeMap<String, [f64; 4]>;

/// Reads `satellite_coordinates_range.csv`: map name → `[LT_lat, LT_lon,
/// RB_lat, RB_lon]`. Missing columns are an error naming the file and
/// column; bad rows are warnings naming the line.
pub fn read_range_csv(path: &Path) -> Result<(MapRanges, Vec<Warning>)> {
    let text = skyloc_core::fsutil::read_text(path)?;
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let Some((_, header)) = lines.next() else {
        return Err(Error::input(path, "empty CSV (no header)"));
    };
    let index = header_index(header);
    let mut cols = [0usize; 5];
    for (c, name) in cols.iter_mut().zip(RANGE_COLUMNS) {
        *c = column(&index, path, name)?;
    }
    let mut out = BTreeMap::new();
    let mut warnings = Vec::new();
    for (i, line) in lines {
        let fields = split_csv(line);
        let name = fields.get(cols[0]).cloned().unwrap_or_default();
        let values: Option<Vec<f64>> = cols[1..]
            .iter()
            .map(|&c| fields.get(c)?.parse::<f64>().ok().filter(|v| v.is_finite()))
            .collect();
        match values {
            Some(v) if !name.is_empty() && v[0] > v[2] && v[3] > v[1] => {
                out.insert(name, [v[0], v[1], v[2], v[3]]);
            }
            _ => warnings.push(warn(
                &name,
                format!(
                    "{}:{}: bad map range row (needs a name and LT_lat > RB_lat, RB_lon > LT_lon); skipped",
                    path.display(),
                    i + 1
                ),
            )),
        }
    }
    Ok((out, warnings))
}

/// The georeference of a map from its range-CSV corners.
pub fn geotransform_from_corners(corners: [f64; 4], width: usize, height: usize) -> GeoTransform {
    let [lt_lat, lt_lon, rb_lat, rb_lon] = corners;
    GeoTransform::north_up(
        lt_lon,
        lt_lat,
        (rb_lon - lt_lon) / width as f64,
        (lt_lat - rb_lat) / height as f64,
    )
}

/// `YYYY-MM-DD HH:MM[:SS]` (also `/` or `:` in the date, `T` between) to
/// seconds since 1970-01-01 of the same clock.
fn parse_date(s: &str) -> Option<f64> {
    let s = s.trim();
    let (date, time) = s.split_once([' ', 'T'])?;
    let d: Vec<i64> = date
        .split([':', '-', '/'])
        .map(|p| p.trim().parse().ok())
        .collect::<Option<_>>()?;
    let t: Vec<f64> = time
        .trim()
        .split(':')
        .map(|p| p.trim().parse().ok())
        .collect::<Option<_>>()?;
    let [y, m, day] = d.as_slice() else {
        return None;
    };
    let (hh, mm, ss) = match t.as_slice() {
        [h, m] => (*h, *m, 0.0),
        [h, m, s] => (*h, *m, *s),
        _ => return None,
    };
    if !(1..=12).contains(m) || !(1..=31).contains(day) {
        return None;
    }
    // Days from civil (H. Hinnant).
    let y = if *m <= 2 { y - 1 } else { *y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + day - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    Some(days as f64 * 86_400.0 + hh * 3600.0 + mm * 60.0 + ss)
}

fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

/// The nadir, heading-only world-to-camera pose of a record in `zone`.
pub fn record_pose(r: &VisLocRecord, zone: UtmZone) -> Result<Pose> {
    let utm = lon_lat_to_utm_zone(r.lon, r.lat, zone);
    let q_enu = EulerConvention::YawPitchRoll {
        yaw: r.heading,
        pitch: NADIR_PITCH_DEG,
        roll: 0.0,
    }
    .world_to_camera()?;
    let (s, c) = (-utm.convergence_deg).to_radians().sin_cos();
    let rz = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
    let q = Quat::from_matrix_nearest(&mat_mul(&q_enu.to_rotation_matrix(), &rz))?;
    let centre = [utm.easting, utm.northing, r.height];
    if !centre.iter().all(|v| v.is_finite()) {
        return Err(Error::params(format!(
            "{}: non-finite camera position",
            r.filename
        )));
    }
    Ok(Pose::from_rotation_and_center(q, centre))
}

fn image_size(path: &Path) -> std::result::Result<(u32, u32), String> {
    image::ImageReader::open(path)
        .map_err(|e| format!("cannot open the image: {e}"))?
        .with_guessed_format()
        .map_err(|e| format!("cannot read the image: {e}"))?
        .into_dimensions()
        .map_err(|e| format!("cannot read the image size: {e}"))
}

/// The area id of a flight folder (`.../03` → `"03"`).
fn area_id(dir: &Path) -> String {
    dir.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

impl VisLocFlight {
    /// Converts one UAV-VisLoc flight folder (see the module docs); the
    /// flight, its map georeference and the warnings.
    pub fn read(dir: &Path, params: &VisLocParams) -> Result<Self> {
        params.validate()?;
        let dir = std::fs::canonicalize(dir)
            .ok()
            .filter(|d| d.is_dir())
            .ok_or_else(|| Error::input(dir, "flight folder does not exist or is not a folder"))?;
        let id = area_id(&dir);
        let mut warnings = Vec::new();

        // The flight CSV: <id>.csv, else the only .csv other than the range CSV.
        let csv = {
            let named = dir.join(format!("{id}.csv"));
            if named.is_file() {
                named
            } else {
                let mut found: Vec<PathBuf> = std::fs::read_dir(&dir)
                    .map_err(|e| Error::input(&dir, format!("cannot list the folder: {e}")))?
                    .filter_map(|e| e.ok().map(|e| e.path()))
                    .filter(|p| {
                        skyloc_core::fsutil::extension_lower(p) == "csv"
                            && p.file_name().is_some_and(|n| n != RANGE_CSV)
                    })
                    .collect();
                found.sort();
                match found.as_slice() {
                    [one] => one.clone(),
                    [] => return Err(Error::input(&dir, format!("no flight CSV ({id}.csv)"))),
                    _ => {
                        return Err(Error::input(
                            &dir,
                            format!("no {id}.csv and several other CSV files: {found:?}"),
                        ));
                    }
                }
            }
        };
        let (records, w) = read_flight_csv(&csv, params.heading)?;
        warnings.extend(w);

        // The satellite map.
        let sat_name = format!("satellite{id}.tif");
        let sat = {
            let p = dir.join(&sat_name);
            if p.is_file() {
                p
            } else {
                let mut found: Vec<PathBuf> = std::fs::read_dir(&dir)
                    .map_err(|e| Error::input(&dir, format!("cannot list the folder: {e}")))?
                    .filter_map(|e| e.ok().map(|e| e.path()))
                    .filter(|p| {
                        let n = p
                            .file_name()
                            .map(|n| n.to_string_lossy().to_lowercase())
                            .unwrap_or_default();
                        n.starts_with("satellite") && (n.ends_with(".tif") || n.ends_with(".tiff"))
                    })
                    .collect();
                found.sort();
                found
                    .into_iter()
                    .next()
                    .ok_or_else(|| Error::input(&dir, format!("no satellite map ({sat_name})")))?
            }
        };
        let map_key = sat
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let range_path = match &params.range_csv {
            Some(p) => Some(p.clone()),
            None => [dir.join(RANGE_CSV), dir.join("..").join(RANGE_CSV)]
                .into_iter()
                .find(|p| p.is_file()),
        };
        let corners = match &range_path {
            Some(p) => {
                let (ranges, w) = read_range_csv(p)?;
                warnings.extend(w);
                ranges.get(&map_key).copied()
            }
            None => None,
        };
        let info = read_info(&sat)?;
        let (geo, source) = match (info.geo, info.crs.as_ref().and_then(|c| c.epsg)) {
            (Some(g), Some(VISLOC_MAP_EPSG)) => (g, GeorefSource::GeoTiff),
            (Some(_), Some(other)) if corners.is_none() => {
                return Err(Error::input(
                    &sat,
                    format!(
                        "satellite map is in EPSG:{other}, expected EPSG:{VISLOC_MAP_EPSG}, and the range CSV does not list {map_key:?}"
                    ),
                ));
            }
            _ => match corners {
                Some(c) => (
                    geotransform_from_corners(c, info.width, info.height),
                    GeorefSource::RangeCsv,
                ),
                None => {
                    return Err(Error::input(
                        &sat,
                        format!(
                            "satellite map has no EPSG:4326 georeference and no row {map_key:?} in {}",
                            range_path.as_ref().map_or_else(
                                || format!("{RANGE_CSV} (not found)"),
                                |p| p.display().to_string()
                            )
                        ),
                    ));
                }
            },
        };
        if let (GeorefSource::GeoTiff, Some(c)) = (source, corners) {
            let from_csv = geotransform_from_corners(c, info.width, info.height);
            let [sx, sy] = geo.pixel_size();
            let corner = |g: &GeoTransform, col: f64, row: f64| g.pixel_to_map(col, row);
            let (w, h) = (info.width as f64, info.height as f64);
            let worst = [(0.0, 0.0), (w, h)]
                .iter()
                .map(|&(cc, rr)| {
                    let a = corner(&geo, cc, rr);
                    let b = corner(&from_csv, cc, rr);
                    ((a[0] - b[0]) / sx).abs().max(((a[1] - b[1]) / sy).abs())
                })
                .fold(0.0f64, f64::max);
            if worst > CORNER_TOLERANCE_PX {
                warnings.push(warn(
                    &map_key,
                    format!(
                        "{}: GeoTIFF georeference and range CSV corners differ by {worst:.1} px; using the GeoTIFF",
                        sat.display()
                    ),
                ));
            }
        }
        let [lon_c, lat_c] = geo.pixel_to_map(info.width as f64 / 2.0, info.height as f64 / 2.0);
        let zone = UtmZone::from_lon_lat(lon_c, lat_c)
            .map_err(|e| Error::input(&sat, format!("map centre lon {lon_c}, lat {lat_c}: {e}")))?;
        let map = VisLocMap {
            path: sat.clone(),
            width: info.width,
            height: info.height,
            geo,
            source,
            corners,
            zone,
        };

        // Frames.
        let mut flight = Flight::new(
            params
                .name
                .clone()
                .unwrap_or_else(|| format!("uav-visloc-{id}")),
            Some(Crs::from_epsg(zone.to_epsg())),
        );
        flight.map.ortho = vec![sat.to_string_lossy().into_owned()];
        flight.map.ortho_georef = Some(skyloc_io::flight::MapGeoref {
            crs: Crs::from_epsg(VISLOC_MAP_EPSG),
            geotransform: geo,
        });
        let t0 = records
            .iter()
            .filter_map(|r| r.date.as_deref().and_then(parse_date))
            .fold(f64::INFINITY, f64::min);
        let drone_dir = dir.join("drone");
        let mut frames = Vec::new();
        let mut names = std::collections::BTreeSet::new();
        for r in &records {
            let at = format!("{}:{}", csv.display(), r.line);
            let path = drone_dir.join(&r.filename);
            let name = Path::new(&r.filename)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            if name.is_empty() || name.contains(['/', '\\']) || !names.insert(name.clone()) {
                warnings.push(warn(
                    &r.filename,
                    format!("{at}: empty or repeated frame name {name:?}; skipped"),
                ));
                continue;
            }
            let size = match params.image_size {
                Some([w, h]) => Ok((w, h)),
                None => image_size(&path),
            };
            let (w, h) = match size {
                Ok(s) => s,
                Err(e) => {
                    warnings.push(warn(
                        &name,
                        format!("{at}: {}: {e}; skipped", path.display()),
                    ));
                    continue;
                }
            };
            let pose = match record_pose(r, zone) {
                Ok(p) => p,
                Err(e) => {
                    warnings.push(warn(&name, format!("{at}: {e}; skipped")));
                    continue;
                }
            };
            let cam_name = format!("visloc-{w}x{h}");
            if !flight.cameras.contains_key(&cam_name) {
                let k = Intrinsics::from_fov_hv(w, h, params.hfov_deg, params.vfov_deg)?;
                flight
                    .cameras
                    .insert(cam_name.clone(), FlightCamera::from_intrinsics(&k));
            }
            let timestamp = r
                .date
                .as_deref()
                .and_then(parse_date)
                .filter(|_| t0.is_finite())
                .map_or(0.0, |t| t - t0);
            frames.push(FlightFrame {
                name,
                image: path.to_string_lossy().into_owned(),
                camera: cam_name,
                timestamp,
                pose: PoseRecord::from_pose(&pose),
                prior: None,
                height_above_ground: Some(r.height),
                depth: None,
                cloud: None,
                labels: None,
                variants: BTreeMap::new(),
                caption: None,
                sequence: Some(id.clone()),
            });
        }
        if frames.is_empty() {
            return Err(Error::input(
                &csv,
                format!(
                    "no usable frame ({} warnings: {})",
                    warnings.len(),
                    warnings.first().map_or("", |w| w.message.as_str())
                ),
            ));
        }
        flight.frames = frames;
        flight.generator = serde_json::json!({
            "software": GENERATOR,
            "source": dir.to_string_lossy(),
            "csv": csv.to_string_lossy(),
            "heading_column": params.heading.column(),
            "hfov_deg": params.hfov_deg,
            "vfov_deg": params.vfov_deg,
            "world_frame": format!("UTM zone {}{} (EPSG:{}), z = CSV height, ground z = 0", zone.zone(), if zone.north() { "N" } else { "S" }, zone.to_epsg()),
            "map_crs": format!("EPSG:{VISLOC_MAP_EPSG}"),
            "map_geotransform": geo.coeffs,
            "map_georef_source": match source { GeorefSource::GeoTiff => "geotiff", GeorefSource::RangeCsv => "range-csv" },
        });
        flight
            .validate(&dir)
            .map_err(|e| Error::input(&dir, format!("converted flight is invalid: {e}")))?;
        Ok(Self {
            flight,
            map,
            warnings,
        })
    }

    /// [`read`](Self::read), returning the flight and the warnings.
    pub fn open(dir: &Path, params: &VisLocParams) -> Result<(Flight, Vec<Warning>)> {
        let v = Self::read(dir, params)?;
        Ok((v.flight, v.warnings))
    }
}

#[cfg(test)]
mod tests;

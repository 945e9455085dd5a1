//! The flight folder: skyloc's generic description of one or more drone
//! flights over a map, written by `skyloc-sim` and by the input converters
//! (OpenDroneMap surveys, UAV-VisLoc), read by `skyloc-dataset`.
//!
//! The layout and every field are documented in `docs/FLIGHT_FORMAT.md`. In
//! short, a folder holds `flight.json` ([`Flight`]) and the files it names,
//! by paths relative to the folder (absolute paths are allowed too, for
//! imported surveys that point at their original files):
//!
//! ```text
//! flight.json
//! images/<frame>.png            the drone images (any format `image` reads)
//! variants/<kind>/<frame>.png   degraded versions of the same view (night, ...)
//! depth/<frame>.tif             float32 z-depth along the optical axis, metres, NaN = no hit
//! clouds/<frame>.ply            visible surface points, world frame
//! labels/<frame>.png            per-pixel land-cover class (procedural scenes)
//! map/...                       ortho, DSM and label rasters (GeoTIFF mosaics)
//! ```
//!
//! ## Frames
//!
//! The world frame is the map's projected CRS ([`Flight::crs`]): x = easting,
//! y = northing, z = height, metres (a local metric frame when `crs` is
//! `None`). Poses are **world-to-camera** (`x_cam = R x_world + t`) with a
//! scalar-first unit quaternion; the camera frame is x right, y down, z
//! forward.

use crate::{Error, Location, Result};
use serde::{Deserialize, Serialize};
use skyloc_core::camera::{BrownDistortion, Intrinsics};
use skyloc_core::crs::Crs;
use skyloc_core::fsutil::{read_text, write_bytes_atomic};
use skyloc_core::pose::{Pose, Quat};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The value of [`Flight::format`].
pub const FLIGHT_FORMAT: &str = "skyloc-flight";
/// The version of the format this crate reads and writes.
pub const FLIGHT_VERSION: u32 = 1;
/// The manifest's file name inside a flight folder.
pub const FLIGHT_FILE: &str = "flight.json";
/// Largest accepted deviation of a stored quaternion's norm from 1.
const QUAT_NORM_TOLERANCE: f64 = 1e-6;

/// `flight.json`: cameras, map rasters and frames of a flight folder.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Flight {
    /// Always [`FLIGHT_FORMAT`].
    pub format: String,
    /// Format version, [`FLIGHT_VERSION`].
    pub version: u32,
    /// A human-readable name of the flight (or flight set).
    #[serde(default)]
    pub name: String,
    /// The world frame's CRS; `None` for a local metric frame.
    #[serde(default)]
    pub crs: Option<Crs>,
    /// Cameras by name; frames refer to them.
    pub cameras: BTreeMap<String, FlightCamera>,
    /// The map rasters and cloud of the area.
    #[serde(default)]
    pub map: FlightMap,
    /// The frames, in capture order.
    pub frames: Vec<FlightFrame>,
    /// Free-form record of how the folder was made (software, seed,
    /// parameters); readers ignore it.
    #[serde(default)]
    pub generator: serde_json::Value,
}

/// One camera's intrinsics (pinhole, optional Brown k1/k2 radial terms in
/// normalised coordinates).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlightCamera {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along u, pixels.
    pub fx: f64,
    /// Focal length along v, pixels.
    pub fy: f64,
    /// Principal point u, pixels (pixel-corner convention, centre = width/2).
    pub cx: f64,
    /// Principal point v, pixels.
    pub cy: f64,
    /// Radial distortion k1 (0 for an ideal pinhole).
    #[serde(default)]
    pub k1: f64,
    /// Radial distortion k2.
    #[serde(default)]
    pub k2: f64,
}

impl FlightCamera {
    /// The camera of `intrinsics` without distortion.
    pub fn from_intrinsics(k: &Intrinsics) -> Self {
        Self {
            width: k.width,
            height: k.height,
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            k1: 0.0,
            k2: 0.0,
        }
    }

    /// The pinhole part, checked.
    pub fn intrinsics(&self) -> Result<Intrinsics> {
        Intrinsics::new(self.width, self.height, self.fx, self.fy, self.cx, self.cy)
    }

    /// The radial distortion.
    pub fn distortion(&self) -> BrownDistortion {
        BrownDistortion {
            k1: self.k1,
            k2: self.k2,
        }
    }
}

/// The map of the area: lists of GeoTIFF files forming a mosaic (one file
/// for small maps), in the flight's CRS. The ortho alone may be in another
/// CRS that converts to lon/lat (a UTM zone or EPSG:4326, as the UAV-VisLoc
/// satellite maps); its georeference is then the file's or
/// [`ortho_georef`](Self::ortho_georef).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlightMap {
    /// The georeference of a single ortho file, overriding the file's own
    /// (for maps whose georeference is published beside the image, e.g.
    /// the UAV-VisLoc range CSV).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ortho_georef: Option<MapGeoref>,
    /// Ortho (satellite-like) RGB raster tiles.
    #[serde(default)]
    pub ortho: Vec<String>,
    /// Surface elevation (DSM, float32 metres) raster tiles.
    #[serde(default)]
    pub dsm: Vec<String>,
    /// Land-cover label raster tiles (u8 class per pixel), when known.
    #[serde(default)]
    pub labels: Vec<String>,
    /// A point cloud of the area (LiDAR or photogrammetry), any format
    /// skyloc-core reads.
    #[serde(default)]
    pub cloud: Option<String>,
    /// Names of the label classes, index = class value.
    #[serde(default)]
    pub label_names: Vec<String>,
}

/// A raster's CRS and pixel-to-map transform, given in the flight file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapGeoref {
    /// The CRS of the raster's map coordinates.
    pub crs: Crs,
    /// Pixel (corner convention) to map coordinates.
    pub geotransform: skyloc_core::raster::GeoTransform,
}

/// A world-to-camera pose as stored: scalar-first unit quaternion and
/// translation (`x_cam = R x_world + t`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseRecord {
    /// Rotation, `(w, x, y, z)`, unit norm.
    pub q_wxyz: [f64; 4],
    /// Translation, metres.
    pub t: [f64; 3],
}

impl PoseRecord {
    /// The record of `pose`.
    pub fn from_pose(pose: &Pose) -> Self {
        Self {
            q_wxyz: pose.rotation.to_array(),
            t: pose.translation,
        }
    }

    /// The pose, checking that the quaternion is unit (within 1e-6) and
    /// every number finite.
    pub fn pose(&self) -> Result<Pose> {
        let [w, x, y, z] = self.q_wxyz;
        if !self
            .q_wxyz
            .iter()
            .chain(self.t.iter())
            .all(|v| v.is_finite())
        {
            return Err(Error::invalid("pose has a non-finite value"));
        }
        let norm = (w * w + x * x + y * y + z * z).sqrt();
        if (norm - 1.0).abs() > QUAT_NORM_TOLERANCE {
            return Err(Error::invalid(format!(
                "quaternion norm {norm} is not 1 (tolerance {QUAT_NORM_TOLERANCE})"
            )));
        }
        Ok(Pose {
            rotation: Quat::new(w, x, y, z)?,
            translation: self.t,
        })
    }
}

/// One frame of a flight.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlightFrame {
    /// Unique frame name (used to name derived files).
    pub name: String,
    /// The image, relative to the folder.
    pub image: String,
    /// Name of the camera in [`Flight::cameras`].
    pub camera: String,
    /// Capture time, seconds from the flight start.
    #[serde(default)]
    pub timestamp: f64,
    /// Ground-truth pose (world-to-camera).
    pub pose: PoseRecord,
    /// The noisy prior (GNSS/IMU) pose, when simulated or measured.
    #[serde(default)]
    pub prior: Option<PoseRecord>,
    /// Camera height above the ground under it, metres, when known.
    #[serde(default)]
    pub height_above_ground: Option<f64>,
    /// Depth image (float32 GeoTIFF without georeference, z along the
    /// optical axis in metres, NaN = no surface).
    #[serde(default)]
    pub depth: Option<String>,
    /// Visible surface points of this view, world frame.
    #[serde(default)]
    pub cloud: Option<String>,
    /// Per-pixel label image (u8 PNG).
    #[serde(default)]
    pub labels: Option<String>,
    /// Other renderings of the same view by kind (`"night"`, `"haze"`, ...).
    #[serde(default)]
    pub variants: BTreeMap<String, String>,
    /// A text description of the view (MMGEO's text modality).
    #[serde(default)]
    pub caption: Option<String>,
    /// Which flight of a multi-flight folder this frame belongs to.
    #[serde(default)]
    pub sequence: Option<String>,
}

impl FlightFrame {
    /// The ground-truth pose, checked.
    pub fn pose(&self) -> Result<Pose> {
        self.pose.pose()
    }
}

fn check_path(folder: &Path, what: &str, rel: &str) -> Result<()> {
    if rel.trim().is_empty() {
        return Err(Error::parse(
            folder.join(FLIGHT_FILE),
            Location::File,
            format!("{what} has an empty path"),
        ));
    }
    Ok(())
}

impl Flight {
    /// An empty flight with one camera.
    pub fn new(name: impl Into<String>, crs: Option<Crs>) -> Self {
        Self {
            format: FLIGHT_FORMAT.to_owned(),
            version: FLIGHT_VERSION,
            name: name.into(),
            crs,
            cameras: BTreeMap::new(),
            map: FlightMap::default(),
            frames: Vec::new(),
            generator: serde_json::Value::Null,
        }
    }

    /// Reads and validates `<folder>/flight.json` (see
    /// [`validate`](Self::validate)). Referenced files are not opened.
    pub fn read(folder: impl AsRef<Path>) -> Result<Self> {
        let folder = folder.as_ref();
        let path = folder.join(FLIGHT_FILE);
        let text = read_text(&path)?;
        let flight: Flight = serde_json::from_str(&text).map_err(|e| {
            Error::parse(
                &path,
                Location::Line(e.line() as u64),
                format!("not a flight manifest: {e}"),
            )
        })?;
        flight.validate(folder)?;
        Ok(flight)
    }

    /// Checks format and version, unique frame names, camera references,
    /// camera intrinsics, unit quaternions, finite values and non-empty
    /// paths. Errors name `flight.json`
    /// and the offending frame.
    pub fn validate(&self, folder: &Path) -> Result<()> {
        let path = folder.join(FLIGHT_FILE);
        let bad = |msg: String| Error::parse(&path, Location::File, msg);
        if self.format != FLIGHT_FORMAT {
            return Err(bad(format!(
                "format is {:?}, expected {FLIGHT_FORMAT:?}",
                self.format
            )));
        }
        if self.version != FLIGHT_VERSION {
            return Err(Error::unsupported(
                &path,
                format!(
                    "flight format version {} (this build reads {FLIGHT_VERSION})",
                    self.version
                ),
            ));
        }
        for (name, cam) in &self.cameras {
            cam.intrinsics()
                .map_err(|e| bad(format!("camera {name:?}: {e}")))?;
            if !(cam.k1.is_finite() && cam.k2.is_finite()) {
                return Err(bad(format!("camera {name:?}: non-finite distortion")));
            }
        }
        let map_files = self
            .map
            .ortho
            .iter()
            .chain(&self.map.dsm)
            .chain(&self.map.labels)
            .chain(&self.map.cloud);
        for rel in map_files {
            check_path(folder, "map", rel)?;
        }
        if let Some(g) = &self.map.ortho_georef {
            if self.map.ortho.len() != 1 {
                return Err(bad(format!(
                    "map.ortho_georef needs exactly one ortho file (found {})",
                    self.map.ortho.len()
                )));
            }
            let c = &g.geotransform.coeffs;
            let det = c[1] * c[5] - c[2] * c[4];
            if c.iter().any(|v| !v.is_finite()) || det == 0.0 {
                return Err(bad(format!(
                    "map.ortho_georef: geotransform {c:?} is not finite and invertible"
                )));
            }
        }
        let mut names = BTreeSet::new();
        for frame in &self.frames {
            let fname = &frame.name;
            if fname.is_empty() || fname.contains(['/', '\\']) {
                return Err(bad(format!(
                    "frame name {fname:?} must be non-empty without slashes"
                )));
            }
            if !names.insert(fname.as_str()) {
                return Err(bad(format!("frame name {fname:?} appears twice")));
            }
            if !self.cameras.contains_key(&frame.camera) {
                return Err(bad(format!(
                    "frame {fname:?} uses camera {:?}, which is not in \"cameras\"",
                    frame.camera
                )));
            }
            frame
                .pose()
                .map_err(|e| bad(format!("frame {fname:?}: pose: {e}")))?;
            if let Some(prior) = &frame.prior {
                prior
                    .pose()
                    .map_err(|e| bad(format!("frame {fname:?}: prior: {e}")))?;
            }
            if !frame.timestamp.is_finite()
                || frame.height_above_ground.is_some_and(|h| !h.is_finite())
            {
                return Err(bad(format!("frame {fname:?}: non-finite number")));
            }
            let files = std::iter::once(&frame.image)
                .chain(&frame.depth)
                .chain(&frame.cloud)
                .chain(&frame.labels)
                .chain(frame.variants.values());
            for rel in files {
                check_path(folder, &format!("frame {fname:?}"), rel)?;
            }
        }
        Ok(())
    }

    /// The intrinsics of `frame`'s camera.
    pub fn intrinsics(&self, frame: &FlightFrame) -> Result<Intrinsics> {
        self.cameras
            .get(&frame.camera)
            .ok_or_else(|| Error::invalid(format!("no camera {:?}", frame.camera)))?
            .intrinsics()
    }

    /// The path of a file named in the manifest: relative paths are
    /// relative to `folder` (what skyloc writes), absolute ones are kept
    /// (what importers write to point at the original survey files).
    pub fn resolve(folder: &Path, rel: &str) -> PathBuf {
        folder.join(rel)
    }

    /// Validates and writes `<folder>/flight.json` atomically (pretty JSON,
    /// keys in a fixed order, so equal flights give equal bytes).
    pub fn write(&self, folder: impl AsRef<Path>) -> Result<()> {
        let folder = folder.as_ref();
        self.validate(folder)?;
        let mut text = serde_json::to_string_pretty(self)
            .map_err(|e| Error::invalid(format!("cannot serialise flight: {e}")))?;
        text.push('\n');
        std::fs::create_dir_all(folder).map_err(|e| Error::io(folder, e))?;
        write_bytes_atomic(&folder.join(FLIGHT_FILE), text.as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Flight {
        let mut f = Flight::new("test", Some(Crs::from_epsg(32615)));
        let k = Intrinsics::from_fov(512, 384, 60.0).unwrap();
        f.cameras
            .insert("main".into(), FlightCamera::from_intrinsics(&k));
        let pose = Pose::from_rotation_and_center(
            Quat::from_axis_and_angle([1.0, 0.0, 0.0], std::f64::consts::PI).unwrap(),
            [10.0, 20.0, 120.0],
        );
        f.frames.push(FlightFrame {
            name: "000000".into(),
            image: "images/000000.png".into(),
            camera: "main".into(),
            timestamp: 0.0,
            pose: PoseRecord::from_pose(&pose),
            prior: None,
            height_above_ground: Some(120.0),
            depth: None,
            cloud: None,
            labels: None,
            variants: BTreeMap::new(),
            caption: Some("a field".into()),
            sequence: None,
        });
        f
    }

    #[test]
    fn round_trip_is_identical() {
        let dir = tempfile::tempdir().unwrap();
        let f = sample();
        f.write(dir.path()).unwrap();
        let bytes1 = std::fs::read(dir.path().join(FLIGHT_FILE)).unwrap();
        let g = Flight::read(dir.path()).unwrap();
        assert_eq!(f, g);
        g.write(dir.path()).unwrap();
        let bytes2 = std::fs::read(dir.path().join(FLIGHT_FILE)).unwrap();
        assert_eq!(bytes1, bytes2);
        let c = g.frames[0].pose().unwrap().camera_center();
        assert!((c[2] - 120.0).abs() < 1e-9);
    }

    #[test]
    fn rejects_bad_manifests() {
        let dir = tempfile::tempdir().unwrap();
        let mut f = sample();
        f.frames[0].camera = "other".into();
        let e = f.validate(dir.path()).unwrap_err().to_string();
        assert!(e.contains("flight.json") && e.contains("other"), "{e}");

        let mut f = sample();
        f.frames[0].pose.q_wxyz = [0.9, 0.0, 0.0, 0.0];
        assert!(f.validate(dir.path()).is_err());

        let mut f = sample();
        f.frames[0].image = " ".into();
        assert!(f.validate(dir.path()).is_err());

        let mut f = sample();
        f.frames.push(f.frames[0].clone());
        let e = f.validate(dir.path()).unwrap_err().to_string();
        assert!(e.contains("twice"), "{e}");

        std::fs::write(dir.path().join(FLIGHT_FILE), "{\"format\": 3}").unwrap();
        let e = Flight::read(dir.path()).unwrap_err().to_string();
        assert!(e.contains("flight.json"), "{e}");
    }
}

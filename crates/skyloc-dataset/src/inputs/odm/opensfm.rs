//! OpenSfM / OpenDroneMap reconstruction files: `shots.geojson` (per-photo
//! pose) and `cameras.json` (camera models).

use crate::error::Warning;
use crate::{Error, Result};
use skyloc_core::camera::Intrinsics;
use skyloc_io::flight::FlightCamera;
use std::collections::BTreeMap;
use std::path::Path;

/// One photo of `shots.geojson`.
#[derive(Debug, Clone, PartialEq)]
pub struct OdmShot {
    /// `properties.filename`: the photo's file name.
    pub filename: String,
    /// `properties.rotation`: world-to-camera axis-angle (radians); see
    /// [`ShotsFrame`](super::ShotsFrame) for the world frame.
    pub rotation: [f64; 3],
    /// `properties.translation` when present (ODM >= 2.x): despite the name,
    /// the camera **centre** in the UTM CRS of the reconstruction.
    pub translation: Option<[f64; 3]>,
    /// The Point geometry: camera centre longitude, latitude (degrees,
    /// WGS 84) and altitude (metres, the reconstruction's height).
    pub lon_lat_alt: [f64; 3],
    /// `properties.camera`, when present.
    pub camera: Option<String>,
    /// `properties.focal`: normalised focal (focal / max(width, height)).
    pub focal: Option<f64>,
    /// `properties.width` of the camera model.
    pub width: Option<u32>,
    /// `properties.height` of the camera model.
    pub height: Option<u32>,
}

fn vec3(v: Option<&serde_json::Value>) -> Option<[f64; 3]> {
    let a = v?.as_array()?;
    if a.len() < 3 {
        return None;
    }
    let out = [a[0].as_f64()?, a[1].as_f64()?, a[2].as_f64()?];
    out.iter().all(|x| x.is_finite()).then_some(out)
}

fn positive_u32(v: Option<&serde_json::Value>) -> Option<u32> {
    v?.as_u64()
        .and_then(|x| u32::try_from(x).ok())
        .filter(|x| *x > 0)
}

/// Parses `shots.geojson`. A file that is not a GeoJSON FeatureCollection
/// is an [`Error::Input`] naming it; a feature without a usable filename,
/// rotation or Point geometry is a [`Warning`] and is left out.
pub fn read_shots(path: &Path) -> Result<(Vec<OdmShot>, Vec<Warning>)> {
    let text = skyloc_core::fsutil::read_text(path)?;
    let doc: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
        Error::input(
            path,
            format!(
                "not valid JSON at line {} column {}: {e}",
                e.line(),
                e.column()
            ),
        )
    })?;
    let features = doc
        .get("features")
        .and_then(|f| f.as_array())
        .ok_or_else(|| {
            Error::input(
                path,
                "not a GeoJSON FeatureCollection (no \"features\" list)",
            )
        })?;
    let mut shots = Vec::with_capacity(features.len());
    let mut warnings = Vec::new();
    for (i, feat) in features.iter().enumerate() {
        let props = feat.get("properties");
        let get = |k: &str| props.and_then(|p| p.get(k));
        let name = get("filename").and_then(|v| v.as_str()).map(str::to_string);
        let label = name.clone().unwrap_or_else(|| format!("feature {i}"));
        let fail = |what: &str| Warning {
            frame: label.clone(),
            stage: "input".into(),
            message: format!("{}: feature {i}: {what}; skipped", path.display()),
        };
        let Some(filename) = name.filter(|n| !n.trim().is_empty()) else {
            warnings.push(fail("no \"filename\""));
            continue;
        };
        let Some(rotation) = vec3(get("rotation")) else {
            warnings.push(fail("no finite 3-vector \"rotation\""));
            continue;
        };
        let geometry = feat.get("geometry");
        let is_point = geometry
            .and_then(|g| g.get("type"))
            .and_then(|t| t.as_str())
            == Some("Point");
        let Some(lon_lat_alt) =
            vec3(geometry.and_then(|g| g.get("coordinates"))).filter(|_| is_point)
        else {
            warnings.push(fail("no Point geometry with finite lon, lat, alt"));
            continue;
        };
        let translation = match get("translation") {
            None | Some(serde_json::Value::Null) => None,
            Some(v) => match vec3(Some(v)) {
                Some(t) => Some(t),
                None => {
                    warnings.push(fail("\"translation\" is not a finite 3-vector"));
                    continue;
                }
            },
        };
        shots.push(OdmShot {
            filename,
            rotation,
            translation,
            lon_lat_alt,
            camera: get("camera").and_then(|v| v.as_str()).map(str::to_string),
            focal: get("focal")
                .and_then(|v| v.as_f64())
                .filter(|f| f.is_finite() && *f > 0.0),
            width: positive_u32(get("width")),
            height: positive_u32(get("height")),
        });
    }
    Ok((shots, warnings))
}

/// An OpenSfM camera model (`perspective`, `brown`, `simple_radial`,
/// `radial`): focal lengths and principal-point offsets normalised by
/// `max(width, height)` of the model's image size.
#[derive(Debug, Clone, PartialEq)]
pub struct OpenSfmCamera {
    /// `projection_type`.
    pub projection_type: String,
    /// Image width the model was estimated for.
    pub width: u32,
    /// Image height the model was estimated for.
    pub height: u32,
    /// Normalised focal along x (`focal` or `focal_x`).
    pub focal_x: f64,
    /// Normalised focal along y (`focal` or `focal_y`).
    pub focal_y: f64,
    /// Normalised principal-point offset from the centre (`c_x`, 0 if absent).
    pub c_x: f64,
    /// Normalised principal-point offset (`c_y`).
    pub c_y: f64,
    /// Radial distortion k1.
    pub k1: f64,
    /// Radial distortion k2.
    pub k2: f64,
}

impl OpenSfmCamera {
    /// The camera for an image of `width` x `height` pixels (a resized copy
    /// of the model's image: normalised values scale with
    /// `max(width, height)`, distortion is in normalised coordinates and
    /// does not change).
    pub fn flight_camera(&self, width: u32, height: u32) -> Result<FlightCamera> {
        let k = Intrinsics::from_opensfm_brown(
            width,
            height,
            self.focal_x,
            self.focal_y,
            self.c_x,
            self.c_y,
        )?;
        let mut cam = FlightCamera::from_intrinsics(&k);
        cam.k1 = self.k1;
        cam.k2 = self.k2;
        Ok(cam)
    }
}

/// Projection types with a pinhole + radial model we can represent.
const SUPPORTED_PROJECTIONS: [&str; 4] = ["perspective", "brown", "simple_radial", "radial"];

/// Parses `cameras.json` (`{id: {projection_type, width, height, focal |
/// focal_x/focal_y, c_x, c_y, k1, k2, ...}}`). Errors name the file and the
/// camera (an unsupported projection such as `fisheye` or `spherical`
/// included); tangential terms `p1, p2, k3` are ignored.
pub fn read_cameras(path: &Path) -> Result<BTreeMap<String, OpenSfmCamera>> {
    let text = skyloc_core::fsutil::read_text(path)?;
    let doc: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
        Error::input(
            path,
            format!(
                "not valid JSON at line {} column {}: {e}",
                e.line(),
                e.column()
            ),
        )
    })?;
    let obj = doc
        .as_object()
        .ok_or_else(|| Error::input(path, "not an object of cameras"))?;
    let mut out = BTreeMap::new();
    for (id, cam) in obj {
        let bad = |m: String| Error::input(path, format!("camera {id:?}: {m}"));
        let num = |k: &str| {
            cam.get(k)
                .and_then(|v| v.as_f64())
                .filter(|v| v.is_finite())
        };
        let projection_type = cam
            .get("projection_type")
            .and_then(|v| v.as_str())
            .unwrap_or("perspective")
            .to_string();
        if !SUPPORTED_PROJECTIONS.contains(&projection_type.as_str()) {
            return Err(bad(format!(
                "projection_type {projection_type:?} is not supported (use one of {SUPPORTED_PROJECTIONS:?})"
            )));
        }
        let width =
            positive_u32(cam.get("width")).ok_or_else(|| bad("no positive \"width\"".into()))?;
        let height =
            positive_u32(cam.get("height")).ok_or_else(|| bad("no positive \"height\"".into()))?;
        let focal = num("focal");
        let focal_x = num("focal_x").or(focal);
        let focal_y = num("focal_y").or(focal).or(focal_x);
        let (Some(focal_x), Some(focal_y)) = (focal_x, focal_y) else {
            return Err(bad("no \"focal\" (or \"focal_x\")".into()));
        };
        if focal_x <= 0.0 || focal_y <= 0.0 {
            return Err(bad(format!("focal {focal_x}, {focal_y} must be positive")));
        }
        out.insert(
            id.clone(),
            OpenSfmCamera {
                projection_type,
                width,
                height,
                focal_x,
                focal_y,
                c_x: num("c_x").unwrap_or(0.0),
                c_y: num("c_y").unwrap_or(0.0),
                k1: num("k1").unwrap_or(0.0),
                k2: num("k2").unwrap_or(0.0),
            },
        );
    }
    if out.is_empty() {
        return Err(Error::input(path, "no cameras"));
    }
    Ok(out)
}

//! OpenDroneMap-style real surveys to a [`Flight`].
//!
//! A survey folder holds the photos and the photogrammetry outputs:
//!
//! ```text
//! images/*.JPG                       drone photos with EXIF GPS (+ DJI XMP)
//! odm/ | odm_orthophoto/             odm_orthophoto.tif (required: the map and its CRS)
//! odm/ | odm_dem/                    dsm.tif (optional), dtm.tif (unused)
//! odm/ | odm_report/ | .             shots.geojson (optional: reconstructed poses)
//! odm/ | opensfm/ | .                cameras.json (optional: calibrated cameras)
//! model.laz | odm_georeferencing/odm_georeferenced_model.laz   (optional cloud)
//! ```
//!
//! The [`Flight`] names every file by its **absolute** path (nothing is
//! copied); its world frame is the ortho's UTM CRS (x easting, y northing,
//! z the survey's altitude, metres).
//!
//! ## Poses
//!
//! * **reconstruction** (`shots.geojson` present and
//!   [`OdmParams::use_reconstruction`]): the camera centre is the Point
//!   geometry (lon, lat, alt) projected to the ortho's UTM zone, or the
//!   `translation` property when the file has one (ODM >= 2.x writes the
//!   UTM camera centre there, despite the name; it is checked against the
//!   Point). The `rotation` is OpenSfM's world-to-camera axis-angle
//!   (camera x right, y down, z forward, as ours). Its world frame
//!   ([`ShotsFrame`]): older ODM (files without `translation`, like the
//!   Brighton fixture) copied the rotation of `reconstruction.json`
//!   unchanged, i.e. in OpenSfM's **topocentric** ENU frame (true north at
//!   the reference position); newer ODM multiplies it by the inverse of
//!   the topocentric-to-UTM transform, so it is already in **UTM** grid
//!   axes. Topocentric rotations are turned into grid axes by the grid
//!   convergence γ at the mean camera position:
//!   `R_cam←utm = R_cam←enu · Rz(−γ)` (γ ≈ 0.73° at Brighton).
//! * **exif** (no reconstruction): centre from the EXIF GPS lat/lon in the
//!   ortho's zone and XMP `AbsoluteAltitude` (else the GPS altitude);
//!   rotation from the DJI gimbal yaw/pitch/roll
//!   ([`EulerConvention::YawPitchRoll`](skyloc_core::pose::EulerConvention::YawPitchRoll), true north) turned into grid axes
//!   by the convergence at the photo.
//!
//! With a reconstruction, the EXIF/XMP pose is stored as the frame's
//! `prior` (a real, noisy GNSS/IMU prior). `height_above_ground` is the
//! camera height minus the DSM under the camera (the nadir point), else the
//! XMP `RelativeAltitude` (height above the take-off point).
//!
//! ## Verified on the Brighton fixture (`../shared/data/brighton`)
//!
//! 18 frames, all reconstructed; camera centres equal the Point geometry
//! in UTM 15N to < 1 cm; every optical axis within 2.7° of nadir;
//! `fx = fy = 0.5617 · 1000 = 561.69 px`, `(cx, cy) = (500, 281)`. EXIF GPS
//! vs reconstruction: horizontal distance mean 0.58 m, max 0.95 m. Photos
//! projected through the converted poses onto the DSM correlate with the
//! ortho at 0.45 (−0.03 when turned 180°); a yaw scan peaks at −0.15°,
//! while reading the rotations as UTM (no convergence correction) would
//! put it at +0.73°, which confirms the topocentric frame. The XMP gimbal
//! yaw agrees with the reconstruction within 3.6° (mean −2.4°) on 12
//! photos but is 180° off on the return leg (DJI_0024–0029), where the
//! pixels side with the reconstruction: the EXIF prior is a genuinely bad
//! prior there.
//!
//! Per-frame problems (unreadable photo, no EXIF or GPS, a photo missing
//! from `shots.geojson`, non-finite numbers) give a [`Warning`] and the
//! frame is skipped; whole-input problems (no folder, no photos, no ortho,
//! ortho not in a UTM CRS, DSM in another CRS, corrupt `shots.geojson` or
//! `cameras.json`, no usable frame) are an [`Error::Input`] naming the file
//! or folder.

mod opensfm;
mod photo;

pub use opensfm::{OdmShot, OpenSfmCamera, read_cameras, read_shots};
pub use photo::{DjiXmp, PhotoMeta, parse_dji_xmp, photo_meta_from_bytes, read_photo_meta};

use crate::error::Warning;
use crate::{Error, Result};
use skyloc_core::crs::Crs;
use skyloc_core::elevation::ElevationModel;
use skyloc_core::geodesy::{UtmZone, lon_lat_to_utm_zone};
use skyloc_core::pose::{Mat3, Pose, Quat};
use skyloc_io::flight::{Flight, FlightCamera, FlightFrame, PoseRecord};
use skyloc_io::raster::{RasterInfo, read_f32, read_info};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Name of the generator recorded in [`Flight::generator`].
const GENERATOR: &str = "skyloc-dataset inputs::odm";
/// Pose source names recorded in the generator.
const SOURCE_RECONSTRUCTION: &str = "reconstruction";
/// See [`SOURCE_RECONSTRUCTION`].
const SOURCE_EXIF: &str = "exif";
/// Largest accepted distance between a shot's `translation` and its Point
/// geometry, metres (they are the same point written twice).
const TRANSLATION_POINT_TOLERANCE_M: f64 = 0.1;
/// Largest aspect-ratio mismatch (in pixels of the actual image height)
/// between a camera model and a resized photo.
const ASPECT_TOLERANCE_PX: f64 = 1.0;
/// Photo file extensions read (compared lower case).
const PHOTO_EXTENSIONS: [&str; 2] = ["jpg", "jpeg"];

/// In which world frame `shots.geojson` rotations are written.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ShotsFrame {
    /// Topocentric when the file has no `translation` property (older ODM),
    /// UTM when it has (ODM >= 2.x).
    #[default]
    Auto,
    /// OpenSfM's topocentric ENU frame (true north).
    Topocentric,
    /// The UTM grid axes.
    Utm,
}

/// Options of [`OdmSurvey::open`].
#[derive(Debug, Clone, PartialEq)]
pub struct OdmParams {
    /// Use `shots.geojson` poses when present (else EXIF/XMP poses).
    pub use_reconstruction: bool,
    /// Frame of the `shots.geojson` rotations.
    pub shots_frame: ShotsFrame,
    /// Height above ground from the DSM when one is present (else only the
    /// XMP `RelativeAltitude`).
    pub height_from_dsm: bool,
    /// Flight name; the folder name when `None`.
    pub name: Option<String>,
}

impl Default for OdmParams {
    fn default() -> Self {
        Self {
            use_reconstruction: true,
            shots_frame: ShotsFrame::Auto,
            height_from_dsm: true,
            name: None,
        }
    }
}

/// The files found in a survey folder (absolute paths).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct OdmLayout {
    /// The folder.
    pub dir: PathBuf,
    /// The photo folder.
    pub images: PathBuf,
    /// The orthophoto.
    pub ortho: Option<PathBuf>,
    /// The DSM.
    pub dsm: Option<PathBuf>,
    /// `shots.geojson`.
    pub shots: Option<PathBuf>,
    /// `cameras.json`.
    pub cameras: Option<PathBuf>,
    /// The point cloud.
    pub cloud: Option<PathBuf>,
}

fn first_existing(dir: &Path, candidates: &[&str]) -> Option<PathBuf> {
    candidates.iter().map(|c| dir.join(c)).find(|p| p.is_file())
}

impl OdmLayout {
    /// Finds the files of the survey in `dir` (see the module docs).
    /// Errors when `dir` is not a folder.
    pub fn find(dir: &Path) -> Result<Self> {
        let dir = std::fs::canonicalize(dir)
            .ok()
            .filter(|d| d.is_dir())
            .ok_or_else(|| Error::input(dir, "survey folder does not exist or is not a folder"))?;
        Ok(Self {
            images: dir.join("images"),
            ortho: first_existing(
                &dir,
                &[
                    "odm/odm_orthophoto.tif",
                    "odm_orthophoto/odm_orthophoto.tif",
                    "odm_orthophoto.tif",
                ],
            ),
            dsm: first_existing(&dir, &["odm/dsm.tif", "odm_dem/dsm.tif", "dsm.tif"]),
            shots: first_existing(
                &dir,
                &[
                    "odm/shots.geojson",
                    "odm_report/shots.geojson",
                    "shots.geojson",
                ],
            ),
            cameras: first_existing(
                &dir,
                &["odm/cameras.json", "cameras.json", "opensfm/cameras.json"],
            ),
            cloud: first_existing(
                &dir,
                &[
                    "model.laz",
                    "odm_georeferencing/odm_georeferenced_model.laz",
                    "odm_georeferencing/odm_georeferenced_model.las",
                    "model.las",
                ],
            ),
            dir,
        })
    }
}

/// An OpenDroneMap-style survey folder.
#[derive(Debug, Clone, Copy)]
pub struct OdmSurvey;

/// One photo accepted by the converter, before it becomes a frame.
struct Photo {
    name: String,
    path: PathBuf,
    meta: PhotoMeta,
}

fn path_string(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}

fn warn(frame: &str, message: String) -> Warning {
    Warning {
        frame: frame.to_string(),
        stage: "input".into(),
        message,
    }
}

/// `a · b` for 3 x 3 matrices.
fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

/// The rotation about z by `deg` (counter-clockwise seen from above).
fn rot_z_deg(deg: f64) -> Mat3 {
    let (s, c) = deg.to_radians().sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

/// A world-to-camera rotation given in true-north ENU axes, re-expressed in
/// the UTM grid axes of a place with grid convergence `gamma_deg`
/// (`R_cam←utm = R_cam←enu · Rz(−γ)`; grid north lies γ clockwise of true
/// north, so `v_utm = Rz(γ) v_enu`).
pub fn enu_to_grid_rotation(world_to_camera_enu: &Quat, gamma_deg: f64) -> Result<Quat> {
    let r = mat_mul(
        &world_to_camera_enu.to_rotation_matrix(),
        &rot_z_deg(-gamma_deg),
    );
    Ok(Quat::from_matrix_nearest(&r)?)
}

/// The EXIF/XMP pose of a photo in the UTM `zone` (see the module docs).
pub fn exif_pose(meta: &PhotoMeta, zone: UtmZone) -> Result<Pose> {
    let path = &meta.path;
    let angles = meta
        .dji
        .gimbal_angles()
        .ok_or_else(|| Error::input(path, "no XMP GimbalYawDegree/GimbalPitchDegree"))?;
    let alt = meta
        .altitude_m()
        .ok_or_else(|| Error::input(path, "no AbsoluteAltitude or GPS altitude"))?;
    let utm = lon_lat_to_utm_zone(meta.lon_deg, meta.lat_deg, zone);
    let q_enu = angles.world_to_camera()?;
    let q = enu_to_grid_rotation(&q_enu, utm.convergence_deg)?;
    let c = [utm.easting, utm.northing, alt];
    if !c.iter().all(|v| v.is_finite()) {
        return Err(Error::input(path, "non-finite camera position"));
    }
    Ok(Pose::from_rotation_and_center(q, c))
}

/// The reconstruction pose of a shot in the UTM `zone`. `gamma_deg` is the
/// grid convergence at the topocentric frame's origin (used when the
/// rotation is topocentric).
pub fn shot_pose(shot: &OdmShot, zone: UtmZone, topocentric: bool, gamma_deg: f64) -> Result<Pose> {
    let [lon, lat, alt] = shot.lon_lat_alt;
    let utm = lon_lat_to_utm_zone(lon, lat, zone);
    let point = [utm.easting, utm.northing, alt];
    let centre = match shot.translation {
        Some(t) => {
            let d = (0..3)
                .map(|i| (t[i] - point[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            if d > TRANSLATION_POINT_TOLERANCE_M {
                return Err(Error::input(
                    &shot.filename,
                    format!(
                        "shot translation {t:?} is {d:.3} m from its Point geometry {point:?} \
                         (expected the same camera centre)"
                    ),
                ));
            }
            t
        }
        None => point,
    };
    let q = Quat::from_axis_angle(shot.rotation)?;
    let q = if topocentric {
        enu_to_grid_rotation(&q, gamma_deg)?
    } else {
        q
    };
    if !centre.iter().all(|v| v.is_finite()) {
        return Err(Error::input(&shot.filename, "non-finite camera centre"));
    }
    Ok(Pose::from_rotation_and_center(q, centre))
}

fn list_photos(images: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(images)
        .map_err(|e| Error::input(images, format!("cannot list the photo folder: {e}")))?;
    let mut out: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.is_file()
                && PHOTO_EXTENSIONS.contains(&skyloc_core::fsutil::extension_lower(p).as_str())
        })
        .collect();
    out.sort();
    Ok(out)
}

fn utm_zone_of(info: &RasterInfo, path: &Path) -> Result<(Crs, UtmZone)> {
    let crs = info
        .crs
        .clone()
        .filter(|c| !c.is_empty())
        .ok_or_else(|| Error::input(path, "the orthophoto has no CRS"))?;
    let zone = crs.epsg.and_then(UtmZone::from_epsg).ok_or_else(|| {
        Error::input(
            path,
            format!(
                "the orthophoto CRS {} is not a WGS 84 / UTM zone (EPSG 326xx/327xx)",
                skyloc_core::crs::epsg_label(crs.epsg)
            ),
        )
    })?;
    if info.geo.is_none() {
        return Err(Error::input(path, "the orthophoto has no georeference"));
    }
    Ok((crs, zone))
}

impl OdmSurvey {
    /// Converts the survey in `dir` (see the module docs) to a [`Flight`]
    /// with absolute file paths, plus the per-frame warnings.
    pub fn open(dir: &Path, params: &OdmParams) -> Result<(Flight, Vec<Warning>)> {
        let layout = OdmLayout::find(dir)?;
        let dir = layout.dir.clone();
        let mut warnings = Vec::new();

        // Map and world frame.
        let ortho = layout.ortho.clone().ok_or_else(|| {
            Error::input(
                &dir,
                "no orthophoto (odm/odm_orthophoto.tif or odm_orthophoto/odm_orthophoto.tif)",
            )
        })?;
        let ortho_info = read_info(&ortho)?;
        let (crs, zone) = utm_zone_of(&ortho_info, &ortho)?;
        let dsm_raster = match &layout.dsm {
            Some(dsm) => {
                let info = read_info(dsm)?;
                if info.crs.as_ref().and_then(|c| c.epsg) != crs.epsg {
                    return Err(Error::input(
                        dsm,
                        format!(
                            "DSM CRS {} differs from the orthophoto's {} ({})",
                            skyloc_core::crs::epsg_label(info.crs.as_ref().and_then(|c| c.epsg)),
                            skyloc_core::crs::epsg_label(crs.epsg),
                            ortho.display()
                        ),
                    ));
                }
                if params.height_from_dsm {
                    Some(read_f32(dsm)?)
                } else {
                    None
                }
            }
            None => None,
        };

        // Photos.
        if !layout.images.is_dir() {
            return Err(Error::input(&dir, "no images/ folder"));
        }
        let files = list_photos(&layout.images)?;
        if files.is_empty() {
            return Err(Error::input(&layout.images, "no JPEG photos"));
        }
        let mut photos: Vec<Photo> = Vec::new();
        let mut seen = BTreeSet::new();
        for path in files {
            let file_name = path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let name = path
                .file_stem()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            if !seen.insert(name.clone()) {
                warnings.push(warn(
                    &file_name,
                    format!(
                        "{}: another photo has the frame name {name:?}; skipped",
                        path.display()
                    ),
                ));
                continue;
            }
            match read_photo_meta(&path) {
                Ok(meta) => photos.push(Photo { name, path, meta }),
                Err(e) => warnings.push(warn(&file_name, format!("{e}; skipped"))),
            }
        }

        // Reconstruction.
        let shots = match (&layout.shots, params.use_reconstruction) {
            (Some(p), true) => {
                let (shots, w) = read_shots(p)?;
                warnings.extend(w);
                Some(shots)
            }
            _ => None,
        };
        let cameras = layout.cameras.as_deref().map(read_cameras).transpose()?;
        let source = if shots.is_some() {
            SOURCE_RECONSTRUCTION
        } else {
            SOURCE_EXIF
        };

        let mut flight = Flight::new(
            params.name.clone().unwrap_or_else(|| {
                dir.file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_else(|| "survey".into())
            }),
            Some(crs.clone()),
        );
        flight.map.ortho = vec![path_string(&ortho)];
        flight.map.dsm = layout.dsm.iter().map(|p| path_string(p)).collect();
        flight.map.cloud = layout.cloud.as_deref().map(path_string);

        let mut shot_by_name: BTreeMap<String, &OdmShot> = BTreeMap::new();
        let mut topocentric = false;
        let mut gamma_ref = 0.0;
        if let Some(shots) = &shots {
            for s in shots {
                shot_by_name.entry(s.filename.clone()).or_insert(s);
            }
            let has_translation = shots.iter().any(|s| s.translation.is_some());
            topocentric = match params.shots_frame {
                ShotsFrame::Auto => !has_translation,
                ShotsFrame::Topocentric => true,
                ShotsFrame::Utm => false,
            };
            if !shots.is_empty() {
                let n = shots.len() as f64;
                let lon = shots.iter().map(|s| s.lon_lat_alt[0]).sum::<f64>() / n;
                let lat = shots.iter().map(|s| s.lon_lat_alt[1]).sum::<f64>() / n;
                gamma_ref = lon_lat_to_utm_zone(lon, lat, zone).convergence_deg;
            }
            let photo_names: BTreeSet<String> = photos
                .iter()
                .filter_map(|p| p.path.file_name().map(|n| n.to_string_lossy().into_owned()))
                .collect();
            for s in shots {
                if !photo_names.contains(&s.filename) {
                    warnings.push(warn(
                        &s.filename,
                        format!(
                            "shots.geojson lists {:?}, which is not a readable photo in {}",
                            s.filename,
                            layout.images.display()
                        ),
                    ));
                }
            }
        }

        let t0 = photos
            .iter()
            .filter_map(|p| p.meta.timestamp_s)
            .fold(f64::INFINITY, f64::min);
        let mut frames: Vec<(f64, FlightFrame)> = Vec::new();
        for photo in &photos {
            let file_name = photo
                .path
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let (w, h) = (photo.meta.width, photo.meta.height);
            let exif = exif_pose(&photo.meta, zone);
            let (pose, prior, camera) = if shots.is_some() {
                let Some(shot) = shot_by_name.get(&file_name) else {
                    warnings.push(warn(
                        &photo.name,
                        format!(
                            "{}: not in shots.geojson (not reconstructed); skipped",
                            photo.path.display()
                        ),
                    ));
                    continue;
                };
                let pose = match shot_pose(shot, zone, topocentric, gamma_ref) {
                    Ok(p) => p,
                    Err(e) => {
                        warnings.push(warn(
                            &photo.name,
                            format!("{}: {e}; skipped", photo.path.display()),
                        ));
                        continue;
                    }
                };
                let prior = match exif {
                    Ok(p) => Some(p),
                    Err(e) => {
                        warnings.push(warn(&photo.name, format!("no prior pose: {e}")));
                        None
                    }
                };
                let camera = shot_camera(shot, cameras.as_ref(), &photo.meta);
                (pose, prior, camera)
            } else {
                let pose = match exif {
                    Ok(p) => p,
                    Err(e) => {
                        warnings.push(warn(&photo.name, format!("{e}; skipped")));
                        continue;
                    }
                };
                (pose, None, exif_camera(cameras.as_ref(), &photo.meta))
            };
            let (cam_id, cam) = match camera {
                Ok(c) => c,
                Err(e) => {
                    warnings.push(warn(
                        &photo.name,
                        format!("{}: {e}; skipped", photo.path.display()),
                    ));
                    continue;
                }
            };
            debug_assert_eq!((cam.width, cam.height), (w, h));
            let cam_name = camera_key(&mut flight.cameras, &cam_id, cam);
            let c = pose.camera_center();
            let hag = dsm_raster
                .as_ref()
                .and_then(|d| d.height_at(c[0], c[1]))
                .filter(|g| g.is_finite())
                .map(|g| c[2] - g)
                .or(photo.meta.dji.relative_altitude_m);
            let timestamp = photo
                .meta
                .timestamp_s
                .filter(|_| t0.is_finite())
                .map_or(0.0, |t| t - t0);
            frames.push((
                timestamp,
                FlightFrame {
                    name: photo.name.clone(),
                    image: path_string(&photo.path),
                    camera: cam_name,
                    timestamp,
                    pose: PoseRecord::from_pose(&pose),
                    prior: prior.as_ref().map(PoseRecord::from_pose),
                    height_above_ground: hag,
                    depth: None,
                    cloud: None,
                    labels: None,
                    variants: BTreeMap::new(),
                    caption: None,
                    sequence: None,
                },
            ));
        }
        if frames.is_empty() {
            return Err(Error::input(
                &dir,
                format!(
                    "no usable frame ({} warnings: {})",
                    warnings.len(),
                    warnings.first().map_or("", |w| w.message.as_str())
                ),
            ));
        }
        frames.sort_by(|a, b| a.0.total_cmp(&b.0).then_with(|| a.1.name.cmp(&b.1.name)));
        flight.frames = frames.into_iter().map(|(_, f)| f).collect();
        flight.generator = serde_json::json!({
            "software": GENERATOR,
            "source": path_string(&dir),
            "pose_source": source,
            "shots_rotation_frame": if shots.is_none() { "none" } else if topocentric { "topocentric" } else { "utm" },
            "grid_convergence_deg": gamma_ref,
            "timestamps": "seconds from the earliest EXIF DateTimeOriginal",
            "height_above_ground": if dsm_raster.is_some() { "camera z - DSM at the nadir point, else XMP RelativeAltitude" } else { "XMP RelativeAltitude" },
        });
        flight
            .validate(&dir)
            .map_err(|e| Error::input(&dir, format!("converted flight is invalid: {e}")))?;
        Ok((flight, warnings))
    }
}

/// Inserts `cam` under `id` (or `id@WxH` when `id` is taken by a camera
/// of another image size) and returns the name used.
fn camera_key(cameras: &mut BTreeMap<String, FlightCamera>, id: &str, cam: FlightCamera) -> String {
    let mut key = id.to_string();
    if let Some(existing) = cameras.get(&key) {
        if *existing == cam {
            return key;
        }
        key = format!("{id}@{}x{}", cam.width, cam.height);
    }
    cameras.entry(key.clone()).or_insert(cam);
    key
}

/// Checks that a camera model of `mw x mh` fits a photo of `w x h`
/// (the same aspect ratio within a pixel).
fn check_aspect(mw: u32, mh: u32, w: u32, h: u32) -> std::result::Result<(), String> {
    let expected_h = f64::from(mh) * f64::from(w) / f64::from(mw);
    if (expected_h - f64::from(h)).abs() > ASPECT_TOLERANCE_PX {
        return Err(format!(
            "photo is {w} x {h} but its camera model is {mw} x {mh} (another aspect ratio)"
        ));
    }
    Ok(())
}

/// The camera of a reconstructed shot: its `camera` in `cameras.json`, the
/// only camera of the file, a camera whose size matches the shot's, or the
/// shot's own normalised focal; scaled to the photo's real size.
fn shot_camera(
    shot: &OdmShot,
    cameras: Option<&BTreeMap<String, OpenSfmCamera>>,
    meta: &PhotoMeta,
) -> std::result::Result<(String, FlightCamera), String> {
    let (w, h) = (meta.width, meta.height);
    if let Some(cams) = cameras {
        let found = shot
            .camera
            .as_ref()
            .and_then(|id| cams.get_key_value(id))
            .or_else(|| (cams.len() == 1).then(|| cams.iter().next()).flatten())
            .or_else(|| {
                cams.iter()
                    .find(|(_, c)| Some(c.width) == shot.width && Some(c.height) == shot.height)
            });
        if let Some((id, c)) = found {
            check_aspect(c.width, c.height, w, h)?;
            return Ok((
                id.clone(),
                c.flight_camera(w, h).map_err(|e| e.to_string())?,
            ));
        }
    }
    let focal = shot
        .focal
        .or(meta.normalised_focal())
        .ok_or("no camera model, shot focal or 35 mm focal length")?;
    if let (Some(mw), Some(mh)) = (shot.width, shot.height) {
        check_aspect(mw, mh, w, h)?;
    }
    let k =
        skyloc_core::camera::Intrinsics::from_opensfm(w, h, focal).map_err(|e| e.to_string())?;
    Ok((meta.camera_id(), FlightCamera::from_intrinsics(&k)))
}

/// The camera of an EXIF-only frame: the single `cameras.json` model when
/// present, else the 35 mm focal length (OpenSfM's `focal35 / 36`).
fn exif_camera(
    cameras: Option<&BTreeMap<String, OpenSfmCamera>>,
    meta: &PhotoMeta,
) -> std::result::Result<(String, FlightCamera), String> {
    let (w, h) = (meta.width, meta.height);
    if let Some((id, c)) = cameras.and_then(|c| (c.len() == 1).then(|| c.iter().next()).flatten()) {
        check_aspect(c.width, c.height, w, h)?;
        return Ok((
            id.clone(),
            c.flight_camera(w, h).map_err(|e| e.to_string())?,
        ));
    }
    let focal = meta
        .normalised_focal()
        .ok_or("no FocalLengthIn35mmFilm and no cameras.json")?;
    let k =
        skyloc_core::camera::Intrinsics::from_opensfm(w, h, focal).map_err(|e| e.to_string())?;
    Ok((meta.camera_id(), FlightCamera::from_intrinsics(&k)))
}

#[cfg(test)]
mod tests;

//! Simulated LiDAR scans of a scene's height field.
//!
//! # Frames
//!
//! * The **LiDAR frame** is the sensor's native one: `z` is the spin axis,
//!   azimuth 0 along `+x`, azimuths increase counter-clockwise towards `+y`,
//!   elevations are positive towards `+z`. A beam at azimuth `a`, elevation
//!   `e` has the direction `(cos e cos a, cos e sin a, sin e)`.
//! * `pose` maps the world to the **body** frame the sensor is mounted on
//!   (`x_body = R x_world + t`; a camera pose works too), and
//!   [`LidarParams::mount`] rotates LiDAR-frame vectors into that body frame
//!   (`d_body = mount · d_lidar`). The sensor sits at the body origin (the
//!   pose's centre). With the identity mount and a pose whose rotation is
//!   the identity, the LiDAR frame is the map frame (spin axis up).
//!
//! # Method
//!
//! The scene window within `max_range` of the sensor is fetched with
//! [`Scene::window`] and turned into a `parry3d_f64` [`HeightField`]
//! (vertices at the cell centres, each cell split along its north-west to
//! south-east diagonal like the renderer's mesh; cells with a NaN corner are
//! removed, so beams pass through them). Parry's height field lives in its
//! XZ plane with Y up; the map point `(X, Y, Z)` maps to the local point
//! `(X - Xc, Z, Yc - Y)` around the window centre `(Xc, Yc)` (a proper
//! rotation, det +1), directions likewise; normals map back as
//! `(nx, ny, nz) -> (nx, -nz, ny)`.
//!
//! Each beam is cast with `cast_local_ray_and_get_normal` up to
//! `max_range`; then, keyed by `(seed, beam index)` so that the output does
//! not depend on threads: a dropout draw removes the return with
//! probability `dropout`, and the range gets noise (see
//! [`RangeNoise`]). Returns closer than `min_range` are discarded.
//!
//! **Intensity** = `65535 · ρ · cos θ`, where `ρ` is the Rec. 709 luma of
//! the texture colour at the hit (`0.2126 R + 0.7152 G + 0.0722 B`, scaled
//! to `[0, 1]`) and `θ` the angle between the beam and the surface normal.

use crate::render::RangeNoise;
use crate::render::asprs_class;
use crate::render::rng::SplitMix64;
use crate::scene::{LandCover, Scene, SceneWindow};
use crate::{Error, Result};
use parry3d_f64::math::Vector;
use parry3d_f64::query::{Ray, RayCast};
use parry3d_f64::shape::{HeightField, HeightFieldCellStatus};
use parry3d_f64::utils::Array2;
use rayon::prelude::*;
use skyloc_core::pointcloud::PointCloud;
use skyloc_core::pose::{Pose, Quat};

/// Default vertical field of view, lower edge, degrees.
pub const DEFAULT_V_MIN_DEG: f64 = -15.0;
/// Default vertical field of view, upper edge, degrees.
pub const DEFAULT_V_MAX_DEG: f64 = 15.0;
/// Default vertical resolution (16 channels over 30°), degrees.
pub const DEFAULT_V_RES_DEG: f64 = 2.0;
/// Default horizontal resolution, degrees.
pub const DEFAULT_H_RES_DEG: f64 = 0.2;
/// Default maximum range, metres.
pub const DEFAULT_MAX_RANGE_M: f64 = 100.0;
/// Default minimum range, metres.
pub const DEFAULT_MIN_RANGE_M: f64 = 0.3;
/// Default range noise sigma, metres.
pub const DEFAULT_RANGE_SIGMA_M: f64 = 0.02;
/// Default limit on the height-field window cells.
pub const DEFAULT_MAX_WINDOW_PIXELS: usize = 1 << 22;
/// Most beams of one scan.
pub const MAX_BEAMS: usize = 1 << 24;
/// Full turn, degrees.
const FULL_TURN_DEG: f64 = 360.0;
/// Height-field window growth while searching for one that fits.
const GSD_GROWTH: f64 = 1.05;
/// Depth below the lowest valid height given to NaN vertices (their cells
/// are removed; the value only keeps the height field's bounds finite).
const NAN_FILL_DEPTH_M: f64 = 1.0;
/// Rec. 709 luma weights.
const LUMA: [f64; 3] = [0.2126, 0.7152, 0.0722];
/// Full-scale intensity (LAS convention).
const INTENSITY_SCALE: f64 = 65535.0;
/// Beams per parallel task.
const BEAM_CHUNK: usize = 4096;

/// The frame of the points of [`lidar_scan`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LidarFrame {
    /// Map frame.
    #[default]
    World,
    /// The LiDAR frame (see the [module docs](self)).
    Sensor,
}

/// Parameters of [`lidar_scan`]: a spinning-LiDAR-like pattern.
#[derive(Debug, Clone, PartialEq)]
pub struct LidarParams {
    /// Horizontal field of view, degrees, in `(0, 360]`; a sector is
    /// centred on azimuth 0.
    pub hfov_deg: f64,
    /// Lowest beam elevation, degrees.
    pub v_min_deg: f64,
    /// Highest beam elevation, degrees (`>= v_min_deg`, both in `[-90, 90]`).
    pub v_max_deg: f64,
    /// Azimuth step, degrees.
    pub h_res_deg: f64,
    /// Elevation step, degrees (channels at `v_min + i v_res` up to `v_max`).
    pub v_res_deg: f64,
    /// Maximum range, metres.
    pub max_range: f64,
    /// Minimum range, metres; closer returns are discarded.
    pub min_range: f64,
    /// Range noise (default: 2 cm constant).
    pub range_noise: RangeNoise,
    /// Probability that a return is lost, in `[0, 1]`.
    pub dropout: f64,
    /// Seed of noise and dropout.
    pub seed: u64,
    /// Rotation from the LiDAR frame to the body frame of `pose`.
    pub mount: Quat,
    /// Frame of the output points.
    pub frame: LidarFrame,
    /// GSD of the height field, metres; `None`: the scene's native GSD,
    /// coarsened until the window fits `max_window_pixels`.
    pub gsd: Option<f64>,
    /// Most cells of the height-field window.
    pub max_window_pixels: usize,
}

impl Default for LidarParams {
    fn default() -> Self {
        Self {
            hfov_deg: FULL_TURN_DEG,
            v_min_deg: DEFAULT_V_MIN_DEG,
            v_max_deg: DEFAULT_V_MAX_DEG,
            h_res_deg: DEFAULT_H_RES_DEG,
            v_res_deg: DEFAULT_V_RES_DEG,
            max_range: DEFAULT_MAX_RANGE_M,
            min_range: DEFAULT_MIN_RANGE_M,
            range_noise: RangeNoise {
                sigma_m: DEFAULT_RANGE_SIGMA_M,
                sigma_rel: 0.0,
            },
            dropout: 0.0,
            seed: 0,
            mount: Quat::IDENTITY,
            frame: LidarFrame::World,
            gsd: None,
            max_window_pixels: DEFAULT_MAX_WINDOW_PIXELS,
        }
    }
}

impl LidarParams {
    /// Checks every field's domain.
    pub fn validate(&self) -> Result<()> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !(pos(self.hfov_deg) && self.hfov_deg <= FULL_TURN_DEG) {
            return Err(Error::params(format!(
                "lidar hfov {} must be in (0, 360]",
                self.hfov_deg
            )));
        }
        let ok_v = |v: f64| v.is_finite() && (-90.0..=90.0).contains(&v);
        if !(ok_v(self.v_min_deg) && ok_v(self.v_max_deg) && self.v_max_deg >= self.v_min_deg) {
            return Err(Error::params(format!(
                "lidar vertical fov {}..{} must be within [-90, 90] and ordered",
                self.v_min_deg, self.v_max_deg
            )));
        }
        if !(pos(self.h_res_deg) && pos(self.v_res_deg)) {
            return Err(Error::params(format!(
                "lidar resolutions ({}, {}) must be positive",
                self.h_res_deg, self.v_res_deg
            )));
        }
        if !(pos(self.max_range) && self.min_range.is_finite() && self.min_range >= 0.0)
            || self.min_range >= self.max_range
        {
            return Err(Error::params(format!(
                "lidar range {}..{} must satisfy 0 <= min < max",
                self.min_range, self.max_range
            )));
        }
        if !(0.0..=1.0).contains(&self.dropout) {
            return Err(Error::params(format!(
                "lidar dropout {} must be in [0, 1]",
                self.dropout
            )));
        }
        if let Some(g) = self.gsd
            && !pos(g)
        {
            return Err(Error::params(format!("lidar gsd {g} must be positive")));
        }
        let s = self.range_noise;
        if !(s.sigma_m.is_finite()
            && s.sigma_m >= 0.0
            && s.sigma_rel.is_finite()
            && s.sigma_rel >= 0.0)
        {
            return Err(Error::params(
                "lidar range noise sigmas must be finite and >= 0",
            ));
        }
        if self.max_window_pixels < 4 {
            return Err(Error::params("lidar max_window_pixels must be at least 4"));
        }
        Ok(())
    }

    /// Beam counts `(azimuths, channels)`.
    fn pattern(&self) -> (usize, usize) {
        let full = self.hfov_deg >= FULL_TURN_DEG;
        let steps = (self.hfov_deg / self.h_res_deg).round().max(1.0) as usize;
        let n_h = if full { steps } else { steps + 1 };
        let n_v = ((self.v_max_deg - self.v_min_deg) / self.v_res_deg + 1e-9).floor() as usize + 1;
        (n_h, n_v)
    }

    /// LiDAR-frame direction of beam `(azimuth index, channel)`.
    fn beam(&self, ih: usize, iv: usize, n_h: usize) -> [f64; 3] {
        let full = self.hfov_deg >= FULL_TURN_DEG;
        let a = if full {
            ih as f64 * FULL_TURN_DEG / n_h as f64
        } else {
            -0.5 * self.hfov_deg + ih as f64 * self.h_res_deg
        }
        .to_radians();
        let e = (self.v_min_deg + iv as f64 * self.v_res_deg).to_radians();
        [e.cos() * a.cos(), e.cos() * a.sin(), e.sin()]
    }
}

fn frame_error(c: [f64; 3], reason: impl Into<String>) -> Error {
    Error::Frame {
        frame: format!("lidar at ({:.2}, {:.2}, {:.2})", c[0], c[1], c[2]),
        reason: reason.into(),
    }
}

/// The height field of a window plus its local-frame centre.
struct Field {
    hf: HeightField,
    center: [f64; 2],
    win: SceneWindow,
}

fn build_field(win: SceneWindow) -> Result<Field> {
    let (w, h) = (win.width, win.height);
    if w < 2 || h < 2 || win.elevation.len() != w * h || win.rgb.len() != w * h {
        return Err(Error::Scene(format!(
            "lidar window of {w} x {h} cells is unusable (needs 2 x 2 and matching sizes)"
        )));
    }
    let lowest = win
        .elevation
        .iter()
        .filter(|z| z.is_finite())
        .fold(f64::INFINITY, |m, &z| m.min(f64::from(z)));
    if !lowest.is_finite() {
        return Err(Error::Scene(
            "no valid elevation within the lidar range".into(),
        ));
    }
    let fill = lowest - NAN_FILL_DEPTH_M;
    // Column-major: row index i = window row (parry z), column j = window
    // column (parry x).
    let mut data = Vec::with_capacity(w * h);
    for j in 0..w {
        for i in 0..h {
            let z = win.elevation.get(i * w + j).copied().unwrap_or(f32::NAN);
            data.push(if z.is_finite() { f64::from(z) } else { fill });
        }
    }
    let g = win.gsd;
    let scale = Vector::new((w - 1) as f64 * g, 1.0, (h - 1) as f64 * g);
    let mut hf = HeightField::new(Array2::new(h, w, data), scale);
    let nan = |i: usize, j: usize| win.elevation.get(i * w + j).is_none_or(|z| !z.is_finite());
    for i in 0..h - 1 {
        for j in 0..w - 1 {
            let status = if nan(i, j) || nan(i + 1, j) || nan(i, j + 1) || nan(i + 1, j + 1) {
                HeightFieldCellStatus::CELL_REMOVED
            } else {
                HeightFieldCellStatus::ZIGZAG_SUBDIVISION
            };
            hf.set_cell_status(i, j, status);
        }
    }
    let center = [
        win.origin[0] + 0.5 * w as f64 * g,
        win.origin[1] - 0.5 * h as f64 * g,
    ];
    Ok(Field { hf, center, win })
}

/// Bilinear colour of the window at map `(x, y)` (clamped to the grid).
fn sample_rgb(win: &SceneWindow, x: f64, y: f64) -> [f64; 3] {
    let u = ((x - win.origin[0]) / win.gsd - 0.5).clamp(0.0, (win.width - 1) as f64);
    let v = ((win.origin[1] - y) / win.gsd - 0.5).clamp(0.0, (win.height - 1) as f64);
    let (c, r) = (u.floor() as usize, v.floor() as usize);
    let (c1, r1) = ((c + 1).min(win.width - 1), (r + 1).min(win.height - 1));
    let (fu, fv) = (u - c as f64, v - r as f64);
    let at = |cc: usize, rr: usize| win.rgb.get(rr * win.width + cc).copied().unwrap_or([0; 3]);
    let (p00, p10, p01, p11) = (at(c, r), at(c1, r), at(c, r1), at(c1, r1));
    let mut out = [0.0; 3];
    for (i, o) in out.iter_mut().enumerate() {
        let top = f64::from(p00[i]) * (1.0 - fu) + f64::from(p10[i]) * fu;
        let bottom = f64::from(p01[i]) * (1.0 - fu) + f64::from(p11[i]) * fu;
        *o = top * (1.0 - fv) + bottom * fv;
    }
    out
}

fn sample_label(win: &SceneWindow, x: f64, y: f64) -> u8 {
    let Some(labels) = &win.labels else {
        return LandCover::Unknown as u8;
    };
    let u = ((x - win.origin[0]) / win.gsd - 0.5).clamp(0.0, (win.width - 1) as f64);
    let v = ((win.origin[1] - y) / win.gsd - 0.5).clamp(0.0, (win.height - 1) as f64);
    labels
        .get(v.round() as usize * win.width + u.round() as usize)
        .copied()
        .unwrap_or(0)
}

/// One return: position (output frame), colour, intensity, class.
type Return = ([f64; 3], [u16; 3], f32, u8);

/// Simulates one scan of a spinning LiDAR at `pose` (world-to-body; see the
/// [module docs](self) for frames, the beam pattern and the intensity
/// model). Points come in beam order (azimuth-major, then channel), with
/// colours (`value * 257`), intensity and the ASPRS class of the land cover
/// ([`asprs_class`]).
///
/// Errors: bad parameters; [`Error::Frame`] when the sensor is outside the
/// map or below the ground; scene errors pass through.
pub fn lidar_scan(scene: &dyn Scene, pose: &Pose, params: &LidarParams) -> Result<PointCloud> {
    params.validate()?;
    let info = scene.info();
    let c = pose.camera_center();
    if !c.iter().all(|v| v.is_finite()) {
        return Err(frame_error(c, "sensor position is not finite"));
    }
    if !info.contains(c[0], c[1]) {
        return Err(frame_error(c, "sensor outside the map"));
    }
    if let Some(g) = scene.height_at(c[0], c[1])
        && g >= c[2]
    {
        return Err(frame_error(
            c,
            format!("sensor below ground (ground at {g:.2} m)"),
        ));
    }
    let (n_h, n_v) = params.pattern();
    let n_beams = n_h.saturating_mul(n_v);
    if n_beams > MAX_BEAMS {
        return Err(Error::params(format!(
            "lidar pattern of {n_h} x {n_v} beams exceeds {MAX_BEAMS}"
        )));
    }
    // Height-field window.
    let r = params.max_range;
    let min = [(c[0] - r).max(info.min[0]), (c[1] - r).max(info.min[1])];
    let max = [(c[0] + r).min(info.max[0]), (c[1] + r).min(info.max[1])];
    let gsd = match params.gsd {
        Some(g) => {
            SceneWindow::grid(min, max, g, params.max_window_pixels)?;
            g
        }
        None => {
            let mut g = info.gsd;
            if !(g.is_finite() && g > 0.0) {
                return Err(Error::Scene(format!(
                    "scene native gsd {g} must be positive"
                )));
            }
            let area = (max[0] - min[0]) * (max[1] - min[1]);
            g = g.max((area / params.max_window_pixels as f64).sqrt());
            let mut found = None;
            for _ in 0..200 {
                if SceneWindow::grid(min, max, g, params.max_window_pixels).is_ok() {
                    found = Some(g);
                    break;
                }
                g *= GSD_GROWTH;
            }
            found.ok_or_else(|| Error::params("no lidar window gsd fits the pixel limit"))?
        }
    };
    let field = build_field(scene.window(min, max, gsd)?)?;
    // World-from-LiDAR rotation: Rᵀ · mount.
    let body_to_world = pose.rotation.conjugate();
    let origin = Vector::new(c[0] - field.center[0], c[2], field.center[1] - c[1]);
    let lidar_to_world = body_to_world.multiply(&params.mount);
    let lidar_from_world = lidar_to_world.conjugate();

    let chunks = n_beams.div_ceil(BEAM_CHUNK);
    let returns: Vec<Vec<Return>> = (0..chunks)
        .into_par_iter()
        .map(|chunk| {
            let mut out = Vec::new();
            for beam in chunk * BEAM_CHUNK..((chunk + 1) * BEAM_CHUNK).min(n_beams) {
                if let Some(ret) = cast_beam(
                    &field,
                    params,
                    beam,
                    n_v,
                    n_h,
                    &lidar_to_world,
                    &lidar_from_world,
                    origin,
                    c,
                ) {
                    out.push(ret);
                }
            }
            out
        })
        .collect();
    let n: usize = returns.iter().map(Vec::len).sum();
    let mut cloud = PointCloud {
        positions: Vec::with_capacity(n),
        colors: Some(Vec::with_capacity(n)),
        intensity: Some(Vec::with_capacity(n)),
        classification: Some(Vec::with_capacity(n)),
        ..PointCloud::default()
    };
    for (p, col, i, cls) in returns.into_iter().flatten() {
        cloud.positions.push(p);
        if let Some(v) = cloud.colors.as_mut() {
            v.push(col);
        }
        if let Some(v) = cloud.intensity.as_mut() {
            v.push(i);
        }
        if let Some(v) = cloud.classification.as_mut() {
            v.push(cls);
        }
    }
    cloud.crs = info.crs.clone();
    Ok(cloud)
}

#[allow(clippy::too_many_arguments)]
fn cast_beam(
    field: &Field,
    params: &LidarParams,
    beam: usize,
    n_v: usize,
    n_h: usize,
    lidar_to_world: &Quat,
    lidar_from_world: &Quat,
    origin: Vector,
    c: [f64; 3],
) -> Option<Return> {
    let (ih, iv) = (beam / n_v, beam % n_v);
    let d = lidar_to_world.rotate(params.beam(ih, iv, n_h));
    let ray = Ray::new(origin, Vector::new(d[0], d[2], -d[1]));
    let hit = field
        .hf
        .cast_local_ray_and_get_normal(&ray, params.max_range, true)?;
    let mut rng = SplitMix64::keyed(params.seed, beam as u64);
    if rng.uniform() < params.dropout {
        return None;
    }
    let range = hit.time_of_impact;
    let noisy = params.range_noise.apply(range, &mut rng);
    if !(noisy >= params.min_range && range >= params.min_range) {
        return None;
    }
    let p_true = [
        c[0] + range * d[0],
        c[1] + range * d[1],
        c[2] + range * d[2],
    ];
    let nrm = [hit.normal.x, -hit.normal.z, hit.normal.y];
    let nn = (nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]).sqrt();
    let cos = if nn > 0.0 {
        (-(nrm[0] * d[0] + nrm[1] * d[1] + nrm[2] * d[2]) / nn)
            .abs()
            .min(1.0)
    } else {
        0.0
    };
    let rgb = sample_rgb(&field.win, p_true[0], p_true[1]);
    let luma = (LUMA[0] * rgb[0] + LUMA[1] * rgb[1] + LUMA[2] * rgb[2]) / 255.0;
    let intensity = (INTENSITY_SCALE * luma * cos) as f32;
    let colour = rgb.map(|v| PointCloud::color8_to_16(v.round().clamp(0.0, 255.0) as u8));
    let class = asprs_class(sample_label(&field.win, p_true[0], p_true[1]));
    let p = match params.frame {
        LidarFrame::World => [
            c[0] + noisy * d[0],
            c[1] + noisy * d[1],
            c[2] + noisy * d[2],
        ],
        LidarFrame::Sensor => {
            let dl = lidar_from_world.rotate(d);
            [noisy * dl[0], noisy * dl[1], noisy * dl[2]]
        }
    };
    Some((p, colour, intensity, class))
}

#[cfg(test)]
mod tests;

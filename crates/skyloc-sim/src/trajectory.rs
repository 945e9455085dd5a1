//! Drone trajectories: lawn-mower surveys, waypoint flights and
//! GTA-UAV-like random views, plus noisy GNSS/IMU priors.
//!
//! ## Camera orientation convention
//!
//! A camera attitude is `(heading, pitch, roll)` in degrees:
//!
//! * **heading** (yaw): the compass direction of the image "up" (camera
//!   -y) projected on the ground, measured from north (+y) **clockwise**
//!   (90 = east): the flight direction `f = (sin h, cos h, 0)`.
//! * **pitch**: the off-nadir angle of the optical axis, tilted *towards*
//!   the heading (positive = looking ahead; 0 = nadir).
//! * **roll**: a rotation about the (tilted) optical axis; positive turns
//!   the camera x axis towards its y axis.
//!
//! At nadir the camera axes in world coordinates are `z_c = (0, 0, -1)`,
//! `y_c = -f` (so image up points along the heading), `x_c = y_c × z_c =
//! (cos h, -sin h, 0)` (image right). Pitch `θ` then gives
//! `z' = cos θ z_c - sin θ y_c`, `y' = cos θ y_c + sin θ z_c`; roll `φ`
//! gives `x'' = cos φ x' + sin φ y'`, `y'' = -sin φ x' + cos φ y'`. The
//! world-to-camera rotation matrix has the rows `x'', y'', z'`
//! ([`camera_rotation`]).
//!
//! ## Prior noise model ([`prior_poses`])
//!
//! For frame `k` (in the order given, times `t_k`) with true camera centre
//! `C_k` and true camera-to-world rotation `R_k`:
//!
//! * position: `C'_k = C_k + b_k + w_k` with white noise
//!   `w_k ~ N(0, diag(σ_h², σ_h², σ_v²))` (`horizontal_sigma_m`,
//!   `vertical_sigma_m`) and a first-order Gauss-Markov bias per axis,
//!   stationary: `b_0 ~ N(0, σ_b²)`, `b_k = φ_k b_{k-1} + sqrt(1 - φ_k²) σ_b ξ_k`,
//!   `φ_k = exp(-|t_k - t_{k-1}| / τ)`, `ξ_k ~ N(0, 1)`, with `σ_b` =
//!   `bias_horizontal_sigma_m` for x, y and `bias_vertical_sigma_m` for z,
//!   `τ` = `bias_time_constant_s` (`τ <= 0`: a white bias, `φ = 0`);
//! * attitude: `R'_k = Rz(δψ) R_k Ry(δρ) Rx(δθ)`, where `Rz(δψ)` is a yaw
//!   error about the world z axis, `Ry(δρ)` a roll error about the camera y
//!   axis (the image vertical, i.e. the flight direction of a nadir camera)
//!   and `Rx(δθ)` a pitch error about the camera x axis, all right-handed,
//!   independent per frame, `δψ ~ N(0, yaw_sigma_deg²)`,
//!   `δρ ~ N(0, roll_sigma_deg²)`, `δθ ~ N(0, pitch_sigma_deg²)`.
//!
//! The random numbers come from one SplitMix64 stream seeded by `seed`,
//! drawn per frame in the order: bias x, y, z, white x, y, z, yaw, roll,
//! pitch (normals by Marsaglia's polar method, both values of a pair used).

use crate::degrade::rng::SplitMix64;
use crate::scene::Scene;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use skyloc_core::camera::Intrinsics;
use skyloc_core::pose::{Mat3, Pose, Quat};

/// One planned camera pose.
#[derive(Debug, Clone, PartialEq)]
pub struct TrajectoryFrame {
    /// Frame name (`frame_000042`), unique within a trajectory.
    pub name: String,
    /// Time, seconds from the start of the trajectory.
    pub timestamp: f64,
    /// The true world-to-camera pose.
    pub pose: Pose,
    /// Height of the camera above the ground directly below it, metres.
    pub altitude_agl: f64,
}

/// Frames of a generator, and the planned frames it had to skip.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trajectory {
    /// The frames, in flight order.
    pub frames: Vec<TrajectoryFrame>,
    /// `(frame name, reason)` of every planned frame that was dropped:
    /// the ground height below it is unknown (`Scene::height_at` is `None`;
    /// also for fixed map-frame heights, since `altitude_agl` needs it) or
    /// the camera is at or below the ground. Frame names keep the planned
    /// index, so the kept frames may have gaps in their numbering.
    pub skipped: Vec<(String, String)>,
}

/// Default upper limit on the frames one generator may plan.
pub const DEFAULT_MAX_FRAMES: usize = 100_000;

/// The name of planned frame `index`.
pub fn frame_name(index: usize) -> String {
    format!("frame_{index:06}")
}

/// The world-to-camera rotation of the attitude `(heading, pitch, roll)`
/// (degrees) of the module-level convention.
pub fn camera_rotation(heading_deg: f64, pitch_deg: f64, roll_deg: f64) -> Result<Quat> {
    if !(heading_deg.is_finite() && pitch_deg.is_finite() && roll_deg.is_finite()) {
        return Err(Error::params(format!(
            "attitude ({heading_deg}, {pitch_deg}, {roll_deg}) must be finite"
        )));
    }
    Ok(Quat::from_rotation_matrix(&camera_matrix(
        heading_deg,
        pitch_deg,
        roll_deg,
    ))?)
}

fn camera_matrix(heading_deg: f64, pitch_deg: f64, roll_deg: f64) -> Mat3 {
    let (sh, ch) = heading_deg.to_radians().sin_cos();
    let (st, ct) = pitch_deg.to_radians().sin_cos();
    let (sr, cr) = roll_deg.to_radians().sin_cos();
    let x = [ch, -sh, 0.0];
    let y = [-sh, -ch, 0.0];
    let z = [0.0, 0.0, -1.0];
    let lin = |a: f64, u: [f64; 3], b: f64, v: [f64; 3]| {
        [
            a * u[0] + b * v[0],
            a * u[1] + b * v[1],
            a * u[2] + b * v[2],
        ]
    };
    let z1 = lin(ct, z, -st, y);
    let y1 = lin(ct, y, st, z);
    let x2 = lin(cr, x, sr, y1);
    let y2 = lin(-sr, x, cr, y1);
    [x2, y2, z1]
}

/// The world-to-camera pose with camera centre `center` and attitude
/// `(heading, pitch, roll)` in degrees ([`camera_rotation`]).
pub fn camera_pose(
    center: [f64; 3],
    heading_deg: f64,
    pitch_deg: f64,
    roll_deg: f64,
) -> Result<Pose> {
    if !center.iter().all(|v| v.is_finite()) {
        return Err(Error::params(format!(
            "camera centre {center:?} is not finite"
        )));
    }
    Ok(Pose::from_rotation_and_center(
        camera_rotation(heading_deg, pitch_deg, roll_deg)?,
        center,
    ))
}

/// Plans a frame at horizontal `(x, y)`: finds the ground, applies the
/// altitude, pushes the frame or the reason it is skipped.
struct Builder<'a> {
    scene: &'a dyn Scene,
    out: Trajectory,
}

impl Builder<'_> {
    #[allow(clippy::too_many_arguments)]
    fn push(
        &mut self,
        index: usize,
        timestamp: f64,
        xy: [f64; 2],
        z: f64,
        z_is_agl: bool,
        attitude: [f64; 3],
    ) -> Result<()> {
        let name = frame_name(index);
        let Some(ground) = self.scene.height_at(xy[0], xy[1]) else {
            self.out.skipped.push((
                name,
                format!("ground height unknown at ({:.2}, {:.2})", xy[0], xy[1]),
            ));
            return Ok(());
        };
        let (zc, agl) = if z_is_agl {
            (ground + z, z)
        } else {
            (z, z - ground)
        };
        if agl.is_nan() || agl <= 0.0 {
            self.out.skipped.push((
                name,
                format!("camera at {zc:.2} m is not above the ground at {ground:.2} m"),
            ));
            return Ok(());
        }
        let pose = camera_pose([xy[0], xy[1], zc], attitude[0], attitude[1], attitude[2])?;
        self.out.frames.push(TrajectoryFrame {
            name,
            timestamp,
            pose,
            altitude_agl: agl,
        });
        Ok(())
    }
}

fn positive(v: f64, what: &str) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::params(format!(
            "{what} = {v} must be finite and positive"
        )))
    }
}

fn fraction(v: f64, what: &str) -> Result<()> {
    if v.is_finite() && (0.0..1.0).contains(&v) {
        Ok(())
    } else {
        Err(Error::params(format!("{what} = {v} must be in [0, 1)")))
    }
}

// ---------------------------------------------------------------------------
// Lawn-mower survey
// ---------------------------------------------------------------------------

/// How the flight altitude is given.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "mode", content = "metres", rename_all = "snake_case")]
pub enum AltitudeMode {
    /// Metres above the ground directly below each frame (terrain
    /// following).
    Agl(f64),
    /// A fixed height in the map frame (mean sea level or the scene's
    /// vertical datum).
    Msl(f64),
}

/// Parameters of [`lawn_mower`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LawnMowerParams {
    /// Survey rectangle `[min, max]` (map x, y); `None` = the scene extent.
    pub area: Option<[[f64; 2]; 2]>,
    /// Flight altitude.
    pub altitude: AltitudeMode,
    /// Overlap of the footprints of adjacent lines, `[0, 1)`.
    pub side_overlap: f64,
    /// Overlap of consecutive footprints along a line, `[0, 1)`.
    pub front_overlap: f64,
    /// Compass heading of the first line, degrees (0 = north, 90 = east);
    /// lines alternate between this heading and the opposite one.
    pub line_heading_deg: f64,
    /// Ground speed, m/s (timestamps = path length / speed).
    pub speed_m_s: f64,
    /// Upper limit on the planned frames (error beyond).
    pub max_frames: usize,
}

impl Default for LawnMowerParams {
    fn default() -> Self {
        Self {
            area: None,
            altitude: AltitudeMode::Agl(120.0),
            side_overlap: 0.6,
            front_overlap: 0.7,
            line_heading_deg: 0.0,
            speed_m_s: 10.0,
            max_frames: DEFAULT_MAX_FRAMES,
        }
    }
}

/// Evenly spaced offsets, centred on 0, covering `[-span/2, span/2]` with
/// footprints of length `foot` spaced `step` apart.
fn centred_offsets(span: f64, foot: f64, step: f64) -> Vec<f64> {
    let n = if span > foot {
        ((span - foot) / step).ceil() as usize + 1
    } else {
        1
    };
    (0..n)
        .map(|i| (i as f64 - (n as f64 - 1.0) / 2.0) * step)
        .collect()
}

/// A boustrophedon survey of a rectangle with a nadir camera whose image
/// top points along the flight direction.
///
/// The footprint of a nadir frame at height `h` above flat ground is
/// `h * width / fx` across track by `h * height / fy` along track. Line
/// spacing = across-track footprint × (1 - side overlap), frame spacing =
/// along-track footprint × (1 - front overlap), exactly; for
/// [`AltitudeMode::Msl`] `h` is the height above the highest ground of the
/// scene (`info().height_range.1`), so the overlaps are at least the
/// requested ones everywhere. Lines are parallel to `line_heading_deg`,
/// their number the smallest that makes the footprints cover the rectangle
/// across track (likewise for frames along track), and the pattern is
/// centred on the rectangle (the coverage may extend past it by less than
/// one spacing). The first line is the left-most seen along the heading;
/// frames of one line share their along-track positions with the next, so
/// side overlaps are exact. Timestamps follow the straight path through
/// all frames at `speed_m_s`.
pub fn lawn_mower(
    scene: &dyn Scene,
    intrinsics: &Intrinsics,
    params: &LawnMowerParams,
) -> Result<Trajectory> {
    intrinsics.validate()?;
    fraction(params.side_overlap, "lawn_mower.side_overlap")?;
    fraction(params.front_overlap, "lawn_mower.front_overlap")?;
    positive(params.speed_m_s, "lawn_mower.speed_m_s")?;
    if !params.line_heading_deg.is_finite() {
        return Err(Error::params("lawn_mower.line_heading_deg must be finite"));
    }
    let info = scene.info();
    let [min, max] = params.area.unwrap_or([info.min, info.max]);
    if !(min.iter().chain(&max).all(|v| v.is_finite()) && max[0] > min[0] && max[1] > min[1]) {
        return Err(Error::params(format!(
            "lawn_mower.area {min:?}..{max:?} is empty or not finite"
        )));
    }
    let (z, z_is_agl, h) = match params.altitude {
        AltitudeMode::Agl(a) => {
            positive(a, "lawn_mower.altitude (agl)")?;
            (a, true, a)
        }
        AltitudeMode::Msl(z) => {
            let h = z - info.height_range.1;
            if !(z.is_finite() && h > 0.0) {
                return Err(Error::params(format!(
                    "lawn_mower.altitude (msl) {z} m is not above the highest ground {} m",
                    info.height_range.1
                )));
            }
            (z, false, h)
        }
    };
    let across = h * f64::from(intrinsics.width) / intrinsics.fx;
    let along = h * f64::from(intrinsics.height) / intrinsics.fy;
    let step_across = across * (1.0 - params.side_overlap);
    let step_along = along * (1.0 - params.front_overlap);
    let (s, c) = params.line_heading_deg.to_radians().sin_cos();
    let u = [s, c]; // along the first line
    let v = [c, -s]; // to its right
    let centre = [(min[0] + max[0]) / 2.0, (min[1] + max[1]) / 2.0];
    let corners = [min, [max[0], min[1]], max, [min[0], max[1]]];
    let extent = |d: [f64; 2]| {
        let p: Vec<f64> = corners
            .iter()
            .map(|q| (q[0] - centre[0]) * d[0] + (q[1] - centre[1]) * d[1])
            .collect();
        p.iter().copied().fold(f64::NEG_INFINITY, f64::max)
            - p.iter().copied().fold(f64::INFINITY, f64::min)
    };
    let lines = centred_offsets(extent(v), across, step_across);
    let stations = centred_offsets(extent(u), along, step_along);
    let planned = lines.len().saturating_mul(stations.len());
    if planned > params.max_frames {
        return Err(Error::params(format!(
            "lawn_mower plans {planned} frames, more than max_frames = {}",
            params.max_frames
        )));
    }
    let mut b = Builder {
        scene,
        out: Trajectory::default(),
    };
    let (mut index, mut t, mut last): (usize, f64, Option<[f64; 2]>) = (0, 0.0, None);
    for (k, &off) in lines.iter().enumerate() {
        let forward = k % 2 == 0;
        let heading = if forward {
            params.line_heading_deg
        } else {
            params.line_heading_deg + 180.0
        };
        for i in 0..stations.len() {
            let a = if forward {
                stations[i]
            } else {
                stations[stations.len() - 1 - i]
            };
            let xy = [
                centre[0] + a * u[0] + off * v[0],
                centre[1] + a * u[1] + off * v[1],
            ];
            if let Some(p) = last {
                t += (xy[0] - p[0]).hypot(xy[1] - p[1]) / params.speed_m_s;
            }
            last = Some(xy);
            b.push(index, t, xy, z, z_is_agl, [heading, 0.0, 0.0])?;
            index += 1;
        }
    }
    Ok(b.out)
}

// ---------------------------------------------------------------------------
// Waypoints
// ---------------------------------------------------------------------------

/// Parameters of [`waypoints`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct WaypointParams {
    /// The waypoints `[x, y, z]`, at least two; `z` in the map frame, or
    /// above the ground when `z_is_agl`.
    pub waypoints: Vec<[f64; 3]>,
    /// Whether the waypoint `z` are heights above the ground (the
    /// interpolated height is added to the ground below each frame).
    pub z_is_agl: bool,
    /// Speed along the 3D polyline, m/s.
    pub speed_m_s: f64,
    /// Time between frames, seconds.
    pub frame_interval_s: f64,
    /// Gimbal off-nadir pitch towards the flight direction, degrees
    /// (`[0, 90)`).
    pub gimbal_pitch_deg: f64,
    /// Upper limit on the planned frames (error beyond).
    pub max_frames: usize,
}

impl Default for WaypointParams {
    fn default() -> Self {
        Self {
            waypoints: Vec::new(),
            z_is_agl: true,
            speed_m_s: 10.0,
            frame_interval_s: 1.0,
            gimbal_pitch_deg: 0.0,
            max_frames: DEFAULT_MAX_FRAMES,
        }
    }
}

/// Frames along a polyline: the camera moves at constant `speed_m_s`
/// along the 3D segments (linear interpolation), one frame every
/// `frame_interval_s` from `t = 0` at the first waypoint up to the last
/// time not after the end (the end itself when it falls on the grid,
/// within 1e-9 s). The heading is that of the segment being flown (at a
/// waypoint, the one starting there); segments with no horizontal extent
/// keep the previous heading (the next one at the start, 0 = north if
/// none).
pub fn waypoints(scene: &dyn Scene, params: &WaypointParams) -> Result<Trajectory> {
    let wp = &params.waypoints;
    if wp.len() < 2 {
        return Err(Error::params(format!(
            "waypoints: need at least 2 waypoints, got {}",
            wp.len()
        )));
    }
    if let Some(p) = wp.iter().find(|p| !p.iter().all(|v| v.is_finite())) {
        return Err(Error::params(format!("waypoints: {p:?} is not finite")));
    }
    positive(params.speed_m_s, "waypoints.speed_m_s")?;
    positive(params.frame_interval_s, "waypoints.frame_interval_s")?;
    if !(params.gimbal_pitch_deg.is_finite() && (0.0..90.0).contains(&params.gimbal_pitch_deg)) {
        return Err(Error::params(format!(
            "waypoints.gimbal_pitch_deg = {} must be in [0, 90)",
            params.gimbal_pitch_deg
        )));
    }
    // Segment lengths and headings.
    let seg: Vec<(f64, Option<f64>)> = wp
        .windows(2)
        .map(|w| {
            let d = [w[1][0] - w[0][0], w[1][1] - w[0][1], w[1][2] - w[0][2]];
            let horiz = d[0].hypot(d[1]);
            let len = horiz.hypot(d[2]);
            let heading = (horiz > 1e-9).then(|| d[0].atan2(d[1]).to_degrees().rem_euclid(360.0));
            (len, heading)
        })
        .collect();
    let mut headings = Vec::with_capacity(seg.len());
    let first = seg.iter().find_map(|s| s.1).unwrap_or(0.0);
    let mut prev = first;
    for s in &seg {
        prev = s.1.unwrap_or(prev);
        headings.push(prev);
    }
    let total: f64 = seg.iter().map(|s| s.0).sum();
    let duration = total / params.speed_m_s;
    let n = (duration / params.frame_interval_s + 1e-9).floor() as usize + 1;
    if n > params.max_frames {
        return Err(Error::params(format!(
            "waypoints plans {n} frames, more than max_frames = {}",
            params.max_frames
        )));
    }
    let mut b = Builder {
        scene,
        out: Trajectory::default(),
    };
    let (mut si, mut start) = (0usize, 0.0f64);
    for k in 0..n {
        let t = k as f64 * params.frame_interval_s;
        let s = (t * params.speed_m_s).min(total);
        while si + 1 < seg.len() && s >= start + seg[si].0 {
            start += seg[si].0;
            si += 1;
        }
        let (len, _) = seg[si];
        let f = if len > 0.0 {
            ((s - start) / len).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let (p, q) = (wp[si], wp[si + 1]);
        let pos = [
            p[0] + f * (q[0] - p[0]),
            p[1] + f * (q[1] - p[1]),
            p[2] + f * (q[2] - p[2]),
        ];
        b.push(
            k,
            t,
            [pos[0], pos[1]],
            pos[2],
            params.z_is_agl,
            [headings[si], params.gimbal_pitch_deg, 0.0],
        )?;
    }
    Ok(b.out)
}

// ---------------------------------------------------------------------------
// GTA-UAV-like random views
// ---------------------------------------------------------------------------

/// Parameters of [`random_views`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RandomViewParams {
    /// Number of planned frames.
    pub n_frames: usize,
    /// Altitude above the ground, uniform in `[min, max]` metres.
    pub altitude_agl_range: [f64; 2],
    /// Standard deviation of the off-nadir pitch before folding, degrees.
    pub pitch_sigma_deg: f64,
    /// Largest off-nadir pitch, degrees (`< 90`).
    pub pitch_max_deg: f64,
    /// Standard deviation of the roll, degrees (0 = no roll, the default,
    /// as GTA-UAV's level camera); clamped to `±pitch_max_deg`.
    pub roll_sigma_deg: f64,
    /// Inset of the sampling area from the scene extent, metres; `None` =
    /// the ground radius of the widest possible footprint (see
    /// [`random_views`]).
    pub margin_m: Option<f64>,
    /// Time between frames (timestamps `i * frame_interval_s`), seconds.
    pub frame_interval_s: f64,
    /// Seed.
    pub seed: u64,
}

impl Default for RandomViewParams {
    fn default() -> Self {
        Self {
            n_frames: 100,
            altitude_agl_range: [100.0, 600.0],
            pitch_sigma_deg: 5.0,
            pitch_max_deg: 20.0,
            roll_sigma_deg: 0.0,
            margin_m: None,
            frame_interval_s: 1.0,
            seed: 0,
        }
    }
}

/// Stream tag of [`random_views`].
const TAG_RANDOM_VIEWS: u64 = 0x5EED_0001;

/// The largest angle between the optical axis and an image-corner ray.
fn half_diagonal_angle(k: &Intrinsics) -> f64 {
    k.corners()
        .iter()
        .map(|c| {
            let n = k.pixel_to_normalised(*c);
            n[0].hypot(n[1]).atan()
        })
        .fold(0.0, f64::max)
}

/// GTA-UAV-like views: frame `i` draws, from its own SplitMix64 stream
/// `(seed, i)`, the position uniformly over the scene extent inset by the
/// margin, the altitude uniformly in `altitude_agl_range` above the ground
/// there, the pitch `min(|N(0, pitch_sigma²)|, pitch_max)` (the sign is
/// folded: the camera always tilts towards its heading, and since the
/// heading is uniform this covers every tilt direction; clipping clamps,
/// it does not resample), the heading uniform in `[0, 360)` and the roll
/// `N(0, roll_sigma²)` clamped to `±pitch_max` (0 by default).
///
/// The default margin is `alt_max * tan(pitch_max + α)`, with `α` the
/// largest angle between the optical axis and an image-corner ray: the
/// ground radius around the nadir point that contains every possible
/// footprint over flat ground, so footprints stay inside the extent.
/// Frames without a known ground height are skipped (no resampling).
pub fn random_views(
    scene: &dyn Scene,
    intrinsics: &Intrinsics,
    params: &RandomViewParams,
) -> Result<Trajectory> {
    intrinsics.validate()?;
    let [a0, a1] = params.altitude_agl_range;
    if !(a0.is_finite() && a1.is_finite() && a0 > 0.0 && a1 >= a0) {
        return Err(Error::params(format!(
            "random_views.altitude_agl_range {:?} must be positive and ordered",
            params.altitude_agl_range
        )));
    }
    let pm = params.pitch_max_deg;
    if !(pm.is_finite() && (0.0..90.0).contains(&pm)) {
        return Err(Error::params(format!(
            "random_views.pitch_max_deg = {pm} must be in [0, 90)"
        )));
    }
    for (v, what) in [
        (params.pitch_sigma_deg, "pitch_sigma_deg"),
        (params.roll_sigma_deg, "roll_sigma_deg"),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(Error::params(format!(
                "random_views.{what} = {v} must be >= 0"
            )));
        }
    }
    if !(params.frame_interval_s.is_finite() && params.frame_interval_s >= 0.0) {
        return Err(Error::params("random_views.frame_interval_s must be >= 0"));
    }
    if params.n_frames > DEFAULT_MAX_FRAMES * 10 {
        return Err(Error::params(format!(
            "random_views.n_frames = {} is too large",
            params.n_frames
        )));
    }
    let margin = match params.margin_m {
        Some(m) if m.is_finite() && m >= 0.0 => m,
        Some(m) => {
            return Err(Error::params(format!(
                "random_views.margin_m = {m} must be >= 0"
            )));
        }
        None => {
            let angle = pm.to_radians() + half_diagonal_angle(intrinsics);
            if angle >= std::f64::consts::FRAC_PI_2 * 0.99 {
                return Err(Error::params(
                    "random_views: the widest footprint reaches the horizon; give margin_m",
                ));
            }
            a1 * angle.tan()
        }
    };
    let info = scene.info();
    let (lo, hi) = (
        [info.min[0] + margin, info.min[1] + margin],
        [info.max[0] - margin, info.max[1] - margin],
    );
    if !(hi[0] >= lo[0] && hi[1] >= lo[1]) {
        return Err(Error::params(format!(
            "random_views: the extent {:?}..{:?} inset by the margin {margin:.1} m is empty",
            info.min, info.max
        )));
    }
    let mut b = Builder {
        scene,
        out: Trajectory::default(),
    };
    for i in 0..params.n_frames {
        let mut rng = SplitMix64::stream(params.seed, TAG_RANDOM_VIEWS, i as u64);
        let x = lo[0] + rng.uniform() * (hi[0] - lo[0]);
        let y = lo[1] + rng.uniform() * (hi[1] - lo[1]);
        let alt = a0 + rng.uniform() * (a1 - a0);
        let pitch = (rng.normal() * params.pitch_sigma_deg).abs().min(pm);
        let heading = rng.uniform() * 360.0;
        let roll = (rng.normal() * params.roll_sigma_deg).clamp(-pm, pm);
        b.push(
            i,
            i as f64 * params.frame_interval_s,
            [x, y],
            alt,
            true,
            [heading, pitch, roll],
        )?;
    }
    Ok(b.out)
}

// ---------------------------------------------------------------------------
// Priors
// ---------------------------------------------------------------------------

/// The GNSS/IMU prior noise model of the module docs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PriorNoise {
    /// White horizontal position noise per axis, metres (1 sigma).
    pub horizontal_sigma_m: f64,
    /// White vertical position noise, metres (1 sigma).
    pub vertical_sigma_m: f64,
    /// Gauss-Markov bias time constant, seconds (`<= 0`: white).
    pub bias_time_constant_s: f64,
    /// Stationary sigma of the horizontal bias per axis, metres.
    pub bias_horizontal_sigma_m: f64,
    /// Stationary sigma of the vertical bias, metres.
    pub bias_vertical_sigma_m: f64,
    /// Roll error (about the camera y axis), degrees (1 sigma).
    pub roll_sigma_deg: f64,
    /// Pitch error (about the camera x axis), degrees (1 sigma).
    pub pitch_sigma_deg: f64,
    /// Yaw error (about the world z axis), degrees (1 sigma).
    pub yaw_sigma_deg: f64,
    /// Seed of the noise stream.
    pub seed: u64,
}

impl Default for PriorNoise {
    fn default() -> Self {
        Self {
            horizontal_sigma_m: 2.0,
            vertical_sigma_m: 4.0,
            bias_time_constant_s: 60.0,
            bias_horizontal_sigma_m: 1.0,
            bias_vertical_sigma_m: 2.0,
            roll_sigma_deg: 0.5,
            pitch_sigma_deg: 0.5,
            yaw_sigma_deg: 2.0,
            seed: 0,
        }
    }
}

impl PriorNoise {
    /// No noise at all: the priors equal the truth.
    pub fn none() -> Self {
        Self {
            horizontal_sigma_m: 0.0,
            vertical_sigma_m: 0.0,
            bias_time_constant_s: 0.0,
            bias_horizontal_sigma_m: 0.0,
            bias_vertical_sigma_m: 0.0,
            roll_sigma_deg: 0.0,
            pitch_sigma_deg: 0.0,
            yaw_sigma_deg: 0.0,
            seed: 0,
        }
    }

    /// Errors unless every sigma is finite and `>= 0` and the time
    /// constant is finite.
    pub fn validate(&self) -> Result<()> {
        for (v, what) in [
            (self.horizontal_sigma_m, "horizontal_sigma_m"),
            (self.vertical_sigma_m, "vertical_sigma_m"),
            (self.bias_horizontal_sigma_m, "bias_horizontal_sigma_m"),
            (self.bias_vertical_sigma_m, "bias_vertical_sigma_m"),
            (self.roll_sigma_deg, "roll_sigma_deg"),
            (self.pitch_sigma_deg, "pitch_sigma_deg"),
            (self.yaw_sigma_deg, "yaw_sigma_deg"),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::params(format!(
                    "prior noise {what} = {v} must be finite and >= 0"
                )));
            }
        }
        if !self.bias_time_constant_s.is_finite() {
            return Err(Error::params(
                "prior noise bias_time_constant_s must be finite",
            ));
        }
        Ok(())
    }
}

/// A rotation about a unit axis, as a quaternion (no error: the axes are
/// the constant unit axes).
fn axis_rotation(axis: usize, angle: f64) -> Quat {
    let (s, c) = (0.5 * angle).sin_cos();
    let mut v = [0.0; 3];
    v[axis] = s;
    Quat::new(c, v[0], v[1], v[2]).unwrap_or_default()
}

/// Noisy prior poses of `frames` (one per frame, same order) under the
/// model of the module docs. Errors on invalid noise parameters.
pub fn prior_poses(frames: &[TrajectoryFrame], noise: &PriorNoise) -> Result<Vec<Pose>> {
    noise.validate()?;
    let mut rng = SplitMix64::new(noise.seed);
    let bias_sigma = [
        noise.bias_horizontal_sigma_m,
        noise.bias_horizontal_sigma_m,
        noise.bias_vertical_sigma_m,
    ];
    let white = [
        noise.horizontal_sigma_m,
        noise.horizontal_sigma_m,
        noise.vertical_sigma_m,
    ];
    let mut bias = [0.0; 3];
    let mut prev_t: Option<f64> = None;
    let mut out = Vec::with_capacity(frames.len());
    for f in frames {
        let phi = match prev_t {
            None => 0.0,
            Some(t0) if noise.bias_time_constant_s > 0.0 => {
                (-(f.timestamp - t0).abs() / noise.bias_time_constant_s).exp()
            }
            Some(_) => 0.0,
        };
        prev_t = Some(f.timestamp);
        let innov = (1.0 - phi * phi).max(0.0).sqrt();
        for (b, s) in bias.iter_mut().zip(bias_sigma) {
            *b = phi * *b + innov * s * rng.normal();
        }
        let mut c = f.pose.camera_center();
        for ((ci, s), b) in c.iter_mut().zip(white).zip(bias) {
            *ci += b + s * rng.normal();
        }
        let yaw = noise.yaw_sigma_deg.to_radians() * rng.normal();
        let roll = noise.roll_sigma_deg.to_radians() * rng.normal();
        let pitch = noise.pitch_sigma_deg.to_radians() * rng.normal();
        let c2w = f.pose.rotation.conjugate();
        let noisy_c2w = axis_rotation(2, yaw)
            .multiply(&c2w)
            .multiply(&axis_rotation(1, roll))
            .multiply(&axis_rotation(0, pitch));
        out.push(Pose::from_rotation_and_center(noisy_c2w.conjugate(), c));
    }
    Ok(out)
}

/// Dead-reckoning drift after GNSS loss ([`drift_priors`]): a horizontal
/// position error that grows linearly in time from 0 at the first frame to
/// `max_horizontal_m` at the last, in a direction that wanders.
///
/// For frames at times `t_k` (in the order given) the offset is
/// `D τ_k (cos ψ_k, sin ψ_k, 0)` with `D` = `max_horizontal_m`,
/// `τ_k = (t_k - t_min) / (t_max - t_min)` (1 for a single frame or when
/// every time is equal), `ψ_0 ~ U[0, 2π)` and
/// `ψ_k = ψ_{k-1} + N(0, heading_walk_deg²)`: an inertial drift (a velocity
/// error integrated over time) whose bound is the radius a user would
/// give the matching stage. The random numbers come from
/// `skyloc_core::rng::SplitMix64::new(seed)`: `ψ_0`, then one normal per
/// later frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DriftParams {
    /// Horizontal drift at the last frame, metres.
    pub max_horizontal_m: f64,
    /// Random-walk step of the drift direction per frame, degrees (1 sigma).
    pub heading_walk_deg: f64,
    /// Seed of the drift stream.
    pub seed: u64,
}

/// Default random-walk step of the drift direction, degrees per frame.
pub const DEFAULT_DRIFT_HEADING_WALK_DEG: f64 = 10.0;

impl Default for DriftParams {
    fn default() -> Self {
        Self {
            max_horizontal_m: 0.0,
            heading_walk_deg: DEFAULT_DRIFT_HEADING_WALK_DEG,
            seed: 0,
        }
    }
}

/// `priors` (one per frame of `timestamps`, same order) moved by the
/// dead-reckoning drift of [`DriftParams`]; the attitude is kept. Errors
/// on a negative or non-finite drift or walk, a non-finite time, or
/// lengths that differ.
pub fn drift_priors(timestamps: &[f64], priors: &[Pose], drift: &DriftParams) -> Result<Vec<Pose>> {
    for (v, what) in [
        (drift.max_horizontal_m, "max_horizontal_m"),
        (drift.heading_walk_deg, "heading_walk_deg"),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(Error::params(format!(
                "prior drift {what} = {v} must be finite and >= 0"
            )));
        }
    }
    if timestamps.len() != priors.len() {
        return Err(Error::params(format!(
            "prior drift: {} timestamps for {} priors",
            timestamps.len(),
            priors.len()
        )));
    }
    if let Some(t) = timestamps.iter().find(|t| !t.is_finite()) {
        return Err(Error::params(format!(
            "prior drift: frame time {t} is not finite"
        )));
    }
    let t_min = timestamps.iter().copied().fold(f64::INFINITY, f64::min);
    let t_max = timestamps.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let span = t_max - t_min;
    let mut rng = skyloc_core::rng::SplitMix64::new(drift.seed);
    let mut heading = std::f64::consts::TAU * rng.uniform();
    let walk = drift.heading_walk_deg.to_radians();
    let mut out = Vec::with_capacity(priors.len());
    for (k, (t, p)) in timestamps.iter().zip(priors).enumerate() {
        if k > 0 {
            heading += walk * rng.normal();
        }
        let tau = if span > 0.0 { (t - t_min) / span } else { 1.0 };
        let r = drift.max_horizontal_m * tau;
        let mut c = p.camera_center();
        c[0] += r * heading.cos();
        c[1] += r * heading.sin();
        out.push(Pose::from_rotation_and_center(p.rotation, c));
    }
    Ok(out)
}

#[cfg(test)]
mod tests;

//! Camera ground footprints: the GTA-UAV formula (`spec-dataset.md` §2),
//! the UAV-VisLoc heading rectangle, and the exact pinhole footprint.
//!
//! * [`gta_footprint`]: the reference formula, reproduced exactly (tilt
//!   `t = |rot_x + 90|` with the sign dropped, a rectangle shifted by
//!   `D = h tan t` and rotated by `Rz(rot_z) Ry(rot_y) Rx(t)`). It is not
//!   the true footprint of a tilted camera (that is a trapezoid); it is
//!   what the published pair files were computed with.
//! * [`visloc_footprint`]: the UAV-VisLoc rectangle in lon/lat.
//! * [`exact_footprint`]: the four image-corner rays intersected with a
//!   ground plane or an elevation model (our default).

use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use skyloc_core::camera::{
    FootprintParams, Intrinsics, footprint_on_elevation, footprint_on_plane,
};
use skyloc_core::elevation::ElevationModel;
use skyloc_core::polygon::Polygon;
use skyloc_core::pose::Pose;

/// `drone_metadata` of a pair record (degrees; `height` is the published
/// one, 10 below the footprint height).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DroneMetadata {
    /// Height above ground as published.
    pub height: f64,
    /// Drone roll.
    pub drone_roll: f64,
    /// Drone pitch.
    pub drone_pitch: f64,
    /// Drone yaw.
    pub drone_yaw: f64,
    /// Camera roll (the formula's `rot_x`).
    pub cam_roll: f64,
    /// Camera pitch (the formula's `rot_y`).
    pub cam_pitch: f64,
    /// Camera yaw (the formula's `rot_z`).
    pub cam_yaw: f64,
}

/// Horizontal FoV of the GTA-UAV published footprints, degrees.
pub const GTA_PUBLISHED_HFOV_DEG: f64 = 74.0;
/// Vertical FoV of the GTA-UAV published footprints, degrees.
pub const GTA_PUBLISHED_VFOV_DEG: f64 = 59.0;
/// The published JSON `height` is this much lower than the height used for
/// the footprints (`h = height + 10`).
pub const GTA_PUBLISHED_HEIGHT_OFFSET: f64 = 10.0;
/// UAV-VisLoc FoV along the heading (the reference's `FOV_H`, which
/// multiplies the heading axis), degrees.
pub const VISLOC_HFOV_DEG: f64 = 33.48;
/// UAV-VisLoc FoV across the heading (the reference's `FOV_V`), degrees.
pub const VISLOC_VFOV_DEG: f64 = 48.44;
/// Earth radius of the UAV-VisLoc metre-to-degree conversion.
pub const VISLOC_EARTH_RADIUS_M: f64 = 6_378_137.0;
/// Tilts at or beyond this (degrees) put the shifted rectangle at infinity.
const MAX_TILT_DEG: f64 = 90.0;
/// FoV must lie strictly inside (0, 180) degrees.
const MAX_FOV_DEG: f64 = 180.0;

/// Inputs of the GTA-UAV footprint formula (§2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GtaFootprintInput {
    /// Height above ground `h` (already `+ 10` for published JSON).
    pub height: f64,
    /// Camera `rot_x` in degrees (−90 = nadir).
    pub rot_x: f64,
    /// Camera `rot_y` in degrees.
    pub rot_y: f64,
    /// Camera `rot_z` in degrees.
    pub rot_z: f64,
    /// Camera ground position x (game frame).
    pub cx: f64,
    /// Camera ground position y (game frame).
    pub cy: f64,
    /// Horizontal FoV, degrees.
    pub hfov_deg: f64,
    /// Vertical FoV, degrees.
    pub vfov_deg: f64,
}

/// Which footprint the pipeline computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum FootprintMode {
    /// The true pinhole footprint ([`exact_footprint`]); our default.
    #[default]
    Exact,
    /// The GTA-UAV formula ([`gta_footprint`]); compatibility mode.
    GtaFormula,
}

/// The ground an exact footprint is cast onto.
#[derive(Clone, Copy)]
pub enum GroundModel<'a> {
    /// The horizontal plane `z = height` (world frame).
    Plane(f64),
    /// An elevation model (DSM / DTM) in the world frame.
    Elevation(&'a dyn ElevationModel),
}

impl std::fmt::Debug for GroundModel<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Plane(z) => write!(f, "Plane({z})"),
            Self::Elevation(_) => write!(f, "Elevation(..)"),
        }
    }
}

fn rot_x(t: f64) -> [[f64; 3]; 3] {
    let (s, c) = t.sin_cos();
    [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
}
fn rot_y(t: f64) -> [[f64; 3]; 3] {
    let (s, c) = t.sin_cos();
    [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
}
fn rot_z(t: f64) -> [[f64; 3]; 3] {
    let (s, c) = t.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}
fn mat_mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

fn check_fov(name: &str, v: f64) -> Result<()> {
    if v > 0.0 && v < MAX_FOV_DEG {
        Ok(())
    } else {
        Err(Error::params(format!(
            "footprint: {name} {v} deg must lie in (0, 180)"
        )))
    }
}

/// The four GTA-UAV footprint corners in the reference's order
/// `P1 (-W/2, -L/2+D)`, `P2 (W/2, -L/2+D)`, `P3 (-W/2, L/2+D)`,
/// `P4 (W/2, L/2+D)`, each rotated by `R = Rz(rot_z) Ry(rot_y) Rx(t)`
/// (z dropped) and shifted by `(cx, cy)`. Not a convex order (P1 P2 P4 P3
/// is); see [`gta_footprint`].
///
/// Errors when `height` is not positive and finite, a FoV is outside
/// (0, 180), an angle is not finite, or the tilt `|rot_x + 90|` is 90° or
/// more (the rectangle would be at infinity).
pub fn gta_footprint_corners(input: &GtaFootprintInput) -> Result<[[f64; 2]; 4]> {
    let i = input;
    if !(i.height > 0.0 && i.height.is_finite()) {
        return Err(Error::params(format!(
            "footprint: height {} must be positive and finite",
            i.height
        )));
    }
    check_fov("hfov", i.hfov_deg)?;
    check_fov("vfov", i.vfov_deg)?;
    if ![i.rot_x, i.rot_y, i.rot_z, i.cx, i.cy]
        .iter()
        .all(|v| v.is_finite())
    {
        return Err(Error::params(format!(
            "footprint: angles / position must be finite, got {i:?}"
        )));
    }
    let tilt = (i.rot_x + 90.0).abs();
    if tilt >= MAX_TILT_DEG {
        return Err(Error::params(format!(
            "footprint: tilt |rot_x + 90| = {tilt} deg puts the footprint at infinity"
        )));
    }
    let w = 2.0 * i.height * (i.hfov_deg.to_radians() / 2.0).tan();
    let l = 2.0 * i.height * (i.vfov_deg.to_radians() / 2.0).tan();
    let d = i.height * tilt.to_radians().tan();
    let rel = [
        [-w / 2.0, -l / 2.0 + d],
        [w / 2.0, -l / 2.0 + d],
        [-w / 2.0, l / 2.0 + d],
        [w / 2.0, l / 2.0 + d],
    ];
    let r = mat_mul(
        &rot_z(i.rot_z.to_radians()),
        &mat_mul(&rot_y(i.rot_y.to_radians()), &rot_x(tilt.to_radians())),
    );
    let mut out = [[0.0; 2]; 4];
    for (o, p) in out.iter_mut().zip(rel) {
        // z = 0 before rotation, so only the first two columns matter.
        *o = [
            i.cx + r[0][0] * p[0] + r[0][1] * p[1],
            i.cy + r[1][0] * p[0] + r[1][1] * p[1],
        ];
    }
    Ok(out)
}

/// The GTA-UAV footprint as a convex, counter-clockwise polygon (the
/// convex hull of [`gta_footprint_corners`], as the reference orders them
/// with `ConvexHull`), in the frame of `(cx, cy)` (game frame for GTA-UAV).
///
/// Errors as [`gta_footprint_corners`].
pub fn gta_footprint(input: &GtaFootprintInput) -> Result<Polygon> {
    let corners = gta_footprint_corners(input)?;
    let poly = Polygon::convex_hull(&corners);
    if poly.len() < 3 || poly.area().is_nan() || poly.area() <= 0.0 {
        return Err(Error::params(format!(
            "footprint: degenerate GTA footprint for {input:?}"
        )));
    }
    Ok(poly)
}

/// The formula's inputs for a published GTA-UAV JSON record: `h = height +
/// 10`, FoV 74 x 59, `rot_x = cam_roll`, `rot_y = cam_pitch`, `rot_z =
/// cam_yaw`, at the camera ground position `(cx, cy)` (game frame).
pub fn gta_published_input(metadata: &DroneMetadata, cx: f64, cy: f64) -> GtaFootprintInput {
    GtaFootprintInput {
        height: metadata.height + GTA_PUBLISHED_HEIGHT_OFFSET,
        rot_x: metadata.cam_roll,
        rot_y: metadata.cam_pitch,
        rot_z: metadata.cam_yaw,
        cx,
        cy,
        hfov_deg: GTA_PUBLISHED_HFOV_DEG,
        vfov_deg: GTA_PUBLISHED_VFOV_DEG,
    }
}

/// The UAV-VisLoc footprint: `[lon, lat]` of the corners in the
/// reference's order top-left, top-right, bottom-left, bottom-right (not a
/// convex order; top-left, top-right, bottom-right, bottom-left is).
///
/// Half extents `h tan(33.48°/2)` **along** the heading and `h
/// tan(48.44°/2)` **across** it: the reference's `FOV_H = 33.48` multiplies
/// the (cos a, sin a) axis, which with `a = (90 - heading) mod 360` (east =
/// 0, north = 90) is the heading direction, and `FOV_V = 48.44` the
/// perpendicular one. We keep that assignment exactly: a landscape image
/// whose top points along the heading, 48.44 deg wide and 33.48 deg tall
/// (the importer's camera, `inputs::visloc`). Offsets in metres are converted with
/// `dlat = dy / R`, `dlon = dx / (R cos lat)`, `R = 6378137`.
pub fn visloc_footprint(lat: f64, lon: f64, height: f64, heading_deg: f64) -> [[f64; 2]; 4] {
    let hh = height * (VISLOC_HFOV_DEG.to_radians() / 2.0).tan();
    let hv = height * (VISLOC_VFOV_DEG.to_radians() / 2.0).tan();
    let a = (90.0 - heading_deg).rem_euclid(360.0).to_radians();
    let (s, c) = a.sin_cos();
    let offsets = [
        [-hh * c - hv * s, -hh * s + hv * c],
        [hh * c - hv * s, hh * s + hv * c],
        [-hh * c + hv * s, -hh * s - hv * c],
        [hh * c + hv * s, hh * s - hv * c],
    ];
    offsets.map(|[dx, dy]| {
        let dlat = (dy / VISLOC_EARTH_RADIUS_M).to_degrees();
        let dlon = (dx / (VISLOC_EARTH_RADIUS_M * lat.to_radians().cos())).to_degrees();
        [lon + dlon, lat + dlat]
    })
}

/// The exact footprint of a pinhole camera: the four image-corner rays
/// intersected with the ground, as a counter-clockwise polygon in the world
/// `(x, y)` frame (skyloc-core's `footprint_on_plane` /
/// `footprint_on_elevation` with default limits).
///
/// Errors when a corner ray misses the ground (at or above the horizon, or
/// no ground within range).
pub fn exact_footprint(
    pose: &Pose,
    intrinsics: &Intrinsics,
    ground: GroundModel<'_>,
) -> Result<Polygon> {
    let poly = match ground {
        GroundModel::Plane(z) => footprint_on_plane(pose, intrinsics, z)?,
        GroundModel::Elevation(model) => {
            footprint_on_elevation(pose, intrinsics, model, &FootprintParams::default())?
        }
    };
    Ok(poly)
}

#[cfg(test)]
mod tests {
    use super::*;
    use skyloc_core::elevation::FlatGround;
    use skyloc_core::pose::EulerConvention;

    fn input(h: f64, rx: f64, ry: f64, rz: f64) -> GtaFootprintInput {
        GtaFootprintInput {
            height: h,
            rot_x: rx,
            rot_y: ry,
            rot_z: rz,
            cx: 100.0,
            cy: -50.0,
            hfov_deg: 90.0,
            vfov_deg: 90.0,
        }
    }

    fn close(a: [f64; 2], b: [f64; 2]) -> bool {
        (a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9
    }

    #[test]
    fn nadir_square_by_hand() {
        // h = 10, fov 90: tan 45 = 1, W = L = 20, D = 0.
        let c = gta_footprint_corners(&input(10.0, -90.0, 0.0, 0.0)).unwrap();
        assert!(close(c[0], [90.0, -60.0]));
        assert!(close(c[1], [110.0, -60.0]));
        assert!(close(c[2], [90.0, -40.0]));
        assert!(close(c[3], [110.0, -40.0]));
        let p = gta_footprint(&input(10.0, -90.0, 0.0, 0.0)).unwrap();
        assert!((p.area() - 400.0).abs() < 1e-9);
        assert!(p.signed_area() > 0.0);
    }

    #[test]
    fn tilt_sign_dropped_and_yaw_rotates() {
        // rot_x = -45 and -135 give the same tilt 45: D = h.
        let a = gta_footprint_corners(&input(10.0, -45.0, 0.0, 0.0)).unwrap();
        let b = gta_footprint_corners(&input(10.0, -135.0, 0.0, 0.0)).unwrap();
        assert_eq!(a, b);
        // Rx(45) of (x, y, 0) = (x, y cos45, y sin45): y' = (y0 + D) cos 45.
        let c45 = std::f64::consts::FRAC_1_SQRT_2;
        assert!(close(a[0], [90.0, -50.0 + (-10.0 + 10.0) * c45]));
        assert!(close(a[3], [110.0, -50.0 + (10.0 + 10.0) * c45]));
        // rot_z = 90: (x, y) -> (-y, x).
        let n = gta_footprint_corners(&input(10.0, -90.0, 0.0, 90.0)).unwrap();
        assert!(close(n[0], [100.0 + 10.0, -50.0 - 10.0]));
        assert!(close(n[3], [100.0 - 10.0, -50.0 + 10.0]));
        // rot_y = 60 scales x by cos 60 (z dropped).
        let r = gta_footprint_corners(&input(10.0, -90.0, 60.0, 0.0)).unwrap();
        assert!(close(r[1], [100.0 + 10.0 * 0.5, -60.0]));
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(gta_footprint(&input(0.0, -90.0, 0.0, 0.0)).is_err());
        assert!(gta_footprint(&input(f64::NAN, -90.0, 0.0, 0.0)).is_err());
        assert!(gta_footprint(&input(10.0, 0.0, 0.0, 0.0)).is_err());
        assert!(gta_footprint(&input(10.0, f64::INFINITY, 0.0, 0.0)).is_err());
        let mut i = input(10.0, -90.0, 0.0, 0.0);
        i.hfov_deg = 180.0;
        assert!(gta_footprint(&i).is_err());
    }

    #[test]
    fn published_rules() {
        let m = DroneMetadata {
            height: 190.0,
            drone_roll: 1.0,
            drone_pitch: 2.0,
            drone_yaw: 3.0,
            cam_roll: -80.0,
            cam_pitch: 4.0,
            cam_yaw: 120.0,
        };
        let i = gta_published_input(&m, 5.0, 6.0);
        assert_eq!(i.height, 200.0);
        assert_eq!((i.rot_x, i.rot_y, i.rot_z), (-80.0, 4.0, 120.0));
        assert_eq!((i.hfov_deg, i.vfov_deg), (74.0, 59.0));
        assert_eq!((i.cx, i.cy), (5.0, 6.0));
    }

    #[test]
    fn exact_matches_formula_at_nadir() {
        // The GtaUav Euler convention at nadir looks down with image right =
        // east, up = north: the exact footprint is the formula's rectangle,
        // rotated by rot_z like the formula.
        for rz in [0.0, 30.0, -75.0] {
            let h = 120.0;
            let conv = EulerConvention::GtaUav {
                rot_x: -90.0,
                rot_y: 0.0,
                rot_z: rz,
            };
            let pose = Pose::from_euler(&conv, [100.0, -50.0, h]).unwrap();
            let k = Intrinsics::from_fov_hv(800, 600, 74.0, 59.0).unwrap();
            let exact = exact_footprint(&pose, &k, GroundModel::Plane(0.0)).unwrap();
            let mut i = input(h, -90.0, 0.0, rz);
            i.hfov_deg = 74.0;
            i.vfov_deg = 59.0;
            let formula = gta_footprint(&i).unwrap();
            let iou = skyloc_core::polygon::iou(&exact, &formula);
            assert!(iou > 1.0 - 1e-9, "rz {rz}: iou {iou}");
            let flat = FlatGround { height: 0.0 };
            let e2 = exact_footprint(&pose, &k, GroundModel::Elevation(&flat)).unwrap();
            assert!(skyloc_core::polygon::iou(&e2, &formula) > 1.0 - 1e-6);
        }
    }

    #[test]
    fn visloc_by_hand() {
        // Heading 0 (north): a = 90, cos = 0, sin = 1. Top-left offset =
        // (-hv, -hh)?  x = -hh*0 - hv*1 = -hv, y = -hh*1 + hv*0 = -hh.
        let h = 100.0;
        let hh = h * (VISLOC_HFOV_DEG.to_radians() / 2.0).tan();
        let hv = h * (VISLOC_VFOV_DEG.to_radians() / 2.0).tan();
        let c = visloc_footprint(30.0, 120.0, h, 0.0);
        let r = VISLOC_EARTH_RADIUS_M;
        let lon_tl = 120.0 + (-hv / (r * 30f64.to_radians().cos())).to_degrees();
        let lat_tl = 30.0 + (-hh / r).to_degrees();
        assert!((c[0][0] - lon_tl).abs() < 1e-12 && (c[0][1] - lat_tl).abs() < 1e-12);
        // Heading 90 (east): a = 0: top-right offset = (hh, hv).
        let c = visloc_footprint(30.0, 120.0, h, 90.0);
        assert!((c[1][1] - (30.0 + (hv / r).to_degrees())).abs() < 1e-12);
        assert!(
            (c[1][0] - (120.0 + (hh / (r * 30f64.to_radians().cos())).to_degrees())).abs() < 1e-12
        );
        // The centre of the four corners is the camera.
        let mlon: f64 = c.iter().map(|p| p[0]).sum::<f64>() / 4.0;
        assert!((mlon - 120.0).abs() < 1e-12);
    }
}

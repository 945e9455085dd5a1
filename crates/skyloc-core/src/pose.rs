//! Rotations, rigid poses and similarity transforms.
//!
//! # Conventions
//!
//! * [`Quat`] is a unit quaternion, scalar first `(w, x, y, z)`, Hamilton
//!   product, acting on vectors as an *active* rotation `v' = q v q*`. It is
//!   kept **sign-canonical**: `w > 0`, or, when `w == 0`, the first nonzero
//!   of `x, y, z` is positive. `q` and `-q` are the same rotation; the
//!   canonical form makes the representation unique, so equal rotations have
//!   (up to rounding) equal components.
//! * Rotation matrices are `[[f64; 3]; 3]`, row-major (`m[row][col]`), acting
//!   on column vectors: `v' = M v`.
//! * A [`Pose`] maps **world to camera**: `x_cam = R x_world + t`. The
//!   camera frame is the computer-vision one (x right, y down, z forward
//!   along the optical axis). The camera centre is `C = -Rᵀ t`.
//! * A [`Sim3`] maps `y = s R x + t` with `s > 0`.
//! * Angles of the public API are radians, except the named Euler
//!   conventions of [`EulerConvention`], which are degrees because every file
//!   format that uses them stores degrees.
//!
//! # Euler conventions
//!
//! [`EulerConvention`] names three angle triples found in drone data and
//! converts them to and from the world-to-camera rotation of a [`Pose`]. The
//! world frame is z-up, right-handed and metric: x east, y north, z up
//! (local ENU, UTM easting/northing/height, or the GTA game frame). See the
//! documentation of each variant for its exact definition.

use crate::{Error, Result};

/// A 3 x 3 matrix, row-major (`m[row][col]`).
pub type Mat3 = [[f64; 3]; 3];
/// A 4 x 4 matrix, row-major (`m[row][col]`).
pub type Mat4 = [[f64; 4]; 4];

/// Largest deviation from orthonormality (`max |MᵀM - I|` entry-wise) and
/// from `det M = 1` accepted by the functions that take a rotation matrix.
///
/// Matrices printed with six significant digits pass; anything further from
/// a rotation is rejected with [`Error::InvalidArgument`]. Use
/// [`Quat::from_matrix_nearest`] to project a rougher matrix onto the nearest
/// rotation.
pub const ROTATION_TOLERANCE: f64 = 1e-5;

/// Largest deviation of the last row of a 4 x 4 matrix from `[0, 0, 0, 1]`
/// accepted by [`Pose::from_matrix4`] and [`Sim3::from_matrix4`].
pub const HOMOGENEOUS_ROW_TOLERANCE: f64 = 1e-9;

/// Below this `|cos|` of the middle Euler angle the decomposition is treated
/// as gimbal-locked (see [`EulerConvention`]).
pub const GIMBAL_LOCK_EPS: f64 = 1e-12;

/// Below this norm of the vector part a quaternion's rotation angle is
/// computed from its first-order expansion (avoids `0/0`).
const SMALL_ANGLE_EPS: f64 = 1e-8;

/// Above this dot product [`Quat::slerp`] falls back to normalised linear
/// interpolation, which is exact to rounding there.
const SLERP_LINEAR_THRESHOLD: f64 = 1.0 - 1e-12;

// ---------------------------------------------------------------------------
// Small matrix helpers (plain arrays; shared with the camera module).
// ---------------------------------------------------------------------------

pub(crate) fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    m
}

pub(crate) fn transpose(a: &Mat3) -> Mat3 {
    [
        [a[0][0], a[1][0], a[2][0]],
        [a[0][1], a[1][1], a[2][1]],
        [a[0][2], a[1][2], a[2][2]],
    ]
}

#[cfg(test)]
pub(crate) fn mat_vec(a: &Mat3, v: [f64; 3]) -> [f64; 3] {
    [
        a[0][0] * v[0] + a[0][1] * v[1] + a[0][2] * v[2],
        a[1][0] * v[0] + a[1][1] * v[1] + a[1][2] * v[2],
        a[2][0] * v[0] + a[2][1] * v[1] + a[2][2] * v[2],
    ]
}

fn det3(a: &Mat3) -> f64 {
    a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
        - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
        + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
}

pub(crate) fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

pub(crate) fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub(crate) fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn scale3(s: f64, a: [f64; 3]) -> [f64; 3] {
    [s * a[0], s * a[1], s * a[2]]
}

fn neg(a: [f64; 3]) -> [f64; 3] {
    [-a[0], -a[1], -a[2]]
}

fn all_finite(m: &Mat3) -> bool {
    m.iter().flatten().all(|v| v.is_finite())
}

/// Checks that `m` is a rotation within [`ROTATION_TOLERANCE`]; `what` names
/// the argument in the error message.
fn check_rotation(m: &Mat3, what: &str) -> Result<()> {
    if !all_finite(m) {
        return Err(Error::invalid(format!(
            "{what}: matrix has non-finite entries"
        )));
    }
    let mtm = mat_mul(&transpose(m), m);
    let mut worst: f64 = 0.0;
    for (i, row) in mtm.iter().enumerate() {
        for (j, v) in row.iter().enumerate() {
            let target = if i == j { 1.0 } else { 0.0 };
            worst = worst.max((v - target).abs());
        }
    }
    let det = det3(m);
    if worst > ROTATION_TOLERANCE || (det - 1.0).abs() > ROTATION_TOLERANCE {
        return Err(Error::invalid(format!(
            "{what}: not a rotation matrix (max |MᵀM - I| = {worst:.3e}, det = {det:.6}; tolerance {ROTATION_TOLERANCE:e})"
        )));
    }
    Ok(())
}

/// Rotation about x by `a` radians (right-handed, active).
fn mat_rot_x(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
}

/// Rotation about y by `a` radians (right-handed, active).
fn mat_rot_y(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
}

/// Rotation about z by `a` radians (right-handed, active).
fn mat_rot_z(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

// ---------------------------------------------------------------------------
// Quat
// ---------------------------------------------------------------------------

/// A unit quaternion `(w, x, y, z)`, scalar first, representing a rotation.
///
/// Invariants, established by every constructor and kept by every
/// operation: unit norm (to rounding) and sign-canonical form (`w > 0`, or
/// `w == 0` and the first nonzero of `x, y, z` positive). The fields are
/// private so that the invariants cannot be broken; read them with
/// [`w`](Self::w), [`x`](Self::x), [`y`](Self::y), [`z`](Self::z) or
/// [`to_array`](Self::to_array).
///
/// The rotation acts on column vectors as `v' = q v q*` (active rotation,
/// Hamilton convention), i.e. the same as [`to_rotation_matrix`](Self::to_rotation_matrix)`·v`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quat {
    w: f64,
    x: f64,
    y: f64,
    z: f64,
}

/// Largest deviation of the norm from 1 that [`Quat::from_unit_exact`]
/// accepts (a few ulps of rounding from a normalisation).
pub const UNIT_EXACT_TOLERANCE: f64 = 1e-12;

impl Default for Quat {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Quat {
    /// The identity rotation `(1, 0, 0, 0)`.
    pub const IDENTITY: Quat = Quat {
        w: 1.0,
        x: 0.0,
        y: 0.0,
        z: 0.0,
    };

    /// The identity rotation.
    pub const fn identity() -> Self {
        Self::IDENTITY
    }

    /// A quaternion from its components, normalised and made sign-canonical.
    ///
    /// Errors with [`Error::InvalidArgument`] when a component is not finite
    /// or the norm is zero.
    pub fn new(w: f64, x: f64, y: f64, z: f64) -> Result<Self> {
        let n = (w * w + x * x + y * y + z * z).sqrt();
        if !n.is_finite() || n == 0.0 {
            return Err(Error::invalid(format!(
                "quaternion ({w}, {x}, {y}, {z}) has zero or non-finite norm"
            )));
        }
        Ok(Self::canonical(w / n, x / n, y / n, z / n))
    }

    /// A stored unit quaternion kept bit for bit: unlike [`Quat::new`] it
    /// is not renormalised (which can change the last bits), so a
    /// quaternion written with [`Quat::to_array`] and read back is the same
    /// value. The sign is made canonical.
    ///
    /// Errors with [`Error::InvalidArgument`] when a component is not
    /// finite or the norm differs from 1 by more than
    /// [`UNIT_EXACT_TOLERANCE`].
    pub fn from_unit_exact(w: f64, x: f64, y: f64, z: f64) -> Result<Self> {
        let n = (w * w + x * x + y * y + z * z).sqrt();
        if !n.is_finite() || (n - 1.0).abs() > UNIT_EXACT_TOLERANCE {
            return Err(Error::invalid(format!(
                "quaternion ({w}, {x}, {y}, {z}) is not unit (norm {n}, tolerance {UNIT_EXACT_TOLERANCE})"
            )));
        }
        Ok(Self::canonical(w, x, y, z))
    }

    /// Normalise (norm assumed finite and nonzero) and fix the sign.
    fn normalised(w: f64, x: f64, y: f64, z: f64) -> Self {
        let n = (w * w + x * x + y * y + z * z).sqrt();
        if n > 0.0 && n.is_finite() {
            Self::canonical(w / n, x / n, y / n, z / n)
        } else {
            Self::IDENTITY
        }
    }

    /// Apply the sign convention to an already unit quaternion.
    fn canonical(w: f64, x: f64, y: f64, z: f64) -> Self {
        let flip = if w != 0.0 {
            w < 0.0
        } else if x != 0.0 {
            x < 0.0
        } else if y != 0.0 {
            y < 0.0
        } else {
            z < 0.0
        };
        // `+ 0.0` turns a negative zero into a positive one.
        if flip {
            Self {
                w: -w + 0.0,
                x: -x + 0.0,
                y: -y + 0.0,
                z: -z + 0.0,
            }
        } else {
            Self {
                w: w + 0.0,
                x: x + 0.0,
                y: y + 0.0,
                z: z + 0.0,
            }
        }
    }

    /// The scalar part.
    pub fn w(&self) -> f64 {
        self.w
    }

    /// The x component of the vector part.
    pub fn x(&self) -> f64 {
        self.x
    }

    /// The y component of the vector part.
    pub fn y(&self) -> f64 {
        self.y
    }

    /// The z component of the vector part.
    pub fn z(&self) -> f64 {
        self.z
    }

    /// `[w, x, y, z]`.
    pub fn to_array(&self) -> [f64; 4] {
        [self.w, self.x, self.y, self.z]
    }

    /// The vector part `[x, y, z]`.
    pub fn vector(&self) -> [f64; 3] {
        [self.x, self.y, self.z]
    }

    /// The rotation of `angle` radians about the unit `axis`, right-handed.
    ///
    /// Errors when `axis` has zero or non-finite length or `angle` is not
    /// finite. The axis need not be normalised.
    pub fn from_axis_and_angle(axis: [f64; 3], angle: f64) -> Result<Self> {
        let n = norm(axis);
        if !n.is_finite() || n == 0.0 || !angle.is_finite() {
            return Err(Error::invalid(format!(
                "rotation axis {axis:?} / angle {angle} must be finite with a nonzero axis"
            )));
        }
        let (s, c) = (0.5 * angle).sin_cos();
        let k = s / n;
        Ok(Self::normalised(c, k * axis[0], k * axis[1], k * axis[2]))
    }

    /// The rotation of a rotation vector (axis-angle vector: direction =
    /// axis, length = angle in radians), as used by OpenSfM and OpenCV's
    /// `Rodrigues`. The zero vector is the identity.
    ///
    /// Errors when a component is not finite.
    pub fn from_axis_angle(v: [f64; 3]) -> Result<Self> {
        if !v.iter().all(|c| c.is_finite()) {
            return Err(Error::invalid(format!(
                "rotation vector {v:?} has non-finite components"
            )));
        }
        let theta = norm(v);
        if !theta.is_finite() {
            return Err(Error::invalid(format!("rotation vector {v:?} is too long")));
        }
        let half = 0.5 * theta;
        // sin(θ/2)/θ, with its Taylor series near zero.
        let k = if theta < SMALL_ANGLE_EPS {
            0.5 - theta * theta / 48.0
        } else {
            half.sin() / theta
        };
        Ok(Self::normalised(half.cos(), k * v[0], k * v[1], k * v[2]))
    }

    /// The rotation vector (axis times angle, radians) of this rotation, with
    /// angle in `[0, π]`. The inverse of [`from_axis_angle`](Self::from_axis_angle)
    /// up to the `2π` ambiguity; at exactly `π` the axis sign is the
    /// canonical one.
    pub fn to_axis_angle(&self) -> [f64; 3] {
        let n = norm(self.vector());
        // θ = 2 atan2(|v|, w); factor = θ / |v| (→ 2 / w as |v| → 0).
        let k = if n < SMALL_ANGLE_EPS {
            2.0 / self.w
        } else {
            2.0 * n.atan2(self.w) / n
        };
        scale3(k, self.vector())
    }

    /// The quaternion of a rotation matrix (Shepperd's method: uses the
    /// largest of `trace`, `m00`, `m11`, `m22` as pivot, so it is accurate for
    /// every rotation, including those by π).
    ///
    /// Errors with [`Error::InvalidArgument`] when `m` is not a rotation
    /// within [`ROTATION_TOLERANCE`] (orthonormal with determinant +1).
    pub fn from_rotation_matrix(m: &Mat3) -> Result<Self> {
        check_rotation(m, "Quat::from_rotation_matrix")?;
        Ok(Self::from_rotation_matrix_unchecked(m))
    }

    /// Shepperd's method without the rotation check.
    fn from_rotation_matrix_unchecked(m: &Mat3) -> Self {
        let tr = m[0][0] + m[1][1] + m[2][2];
        let (w, x, y, z);
        if tr >= m[0][0] && tr >= m[1][1] && tr >= m[2][2] {
            let s = 2.0 * (1.0 + tr).max(0.0).sqrt(); // 4w
            w = 0.25 * s;
            x = (m[2][1] - m[1][2]) / s;
            y = (m[0][2] - m[2][0]) / s;
            z = (m[1][0] - m[0][1]) / s;
        } else if m[0][0] >= m[1][1] && m[0][0] >= m[2][2] {
            let s = 2.0 * (1.0 + m[0][0] - m[1][1] - m[2][2]).max(0.0).sqrt(); // 4x
            w = (m[2][1] - m[1][2]) / s;
            x = 0.25 * s;
            y = (m[0][1] + m[1][0]) / s;
            z = (m[0][2] + m[2][0]) / s;
        } else if m[1][1] >= m[2][2] {
            let s = 2.0 * (1.0 - m[0][0] + m[1][1] - m[2][2]).max(0.0).sqrt(); // 4y
            w = (m[0][2] - m[2][0]) / s;
            x = (m[0][1] + m[1][0]) / s;
            y = 0.25 * s;
            z = (m[1][2] + m[2][1]) / s;
        } else {
            let s = 2.0 * (1.0 - m[0][0] - m[1][1] + m[2][2]).max(0.0).sqrt(); // 4z
            w = (m[1][0] - m[0][1]) / s;
            x = (m[0][2] + m[2][0]) / s;
            y = (m[1][2] + m[2][1]) / s;
            z = 0.25 * s;
        }
        Self::normalised(w, x, y, z)
    }

    /// The rotation nearest (in the Frobenius norm) to an arbitrary matrix
    /// with positive determinant, by SVD (`U Vᵀ`). Use for matrices that are
    /// only approximately orthonormal (e.g. printed with few digits, or
    /// estimated linearly).
    ///
    /// Errors when `m` has non-finite entries or `det m <= 0`.
    pub fn from_matrix_nearest(m: &Mat3) -> Result<Self> {
        if !all_finite(m) {
            return Err(Error::invalid(
                "Quat::from_matrix_nearest: non-finite entries",
            ));
        }
        if det3(m) <= 0.0 {
            return Err(Error::invalid(
                "Quat::from_matrix_nearest: determinant is not positive (reflection or singular)",
            ));
        }
        let a = nalgebra::Matrix3::from_fn(|i, j| m[i][j]);
        let svd = a.svd(true, true);
        let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
            return Err(Error::invalid("Quat::from_matrix_nearest: SVD failed"));
        };
        let mut r = u * v_t;
        if r.determinant() < 0.0 {
            // Flip the axis of the smallest singular value (nalgebra sorts
            // singular values in decreasing order).
            let mut u2 = u;
            for i in 0..3 {
                u2[(i, 2)] = -u2[(i, 2)];
            }
            r = u2 * v_t;
        }
        let rm: Mat3 = [
            [r[(0, 0)], r[(0, 1)], r[(0, 2)]],
            [r[(1, 0)], r[(1, 1)], r[(1, 2)]],
            [r[(2, 0)], r[(2, 1)], r[(2, 2)]],
        ];
        Ok(Self::from_rotation_matrix_unchecked(&rm))
    }

    /// The rotation matrix `R` with `R v = q v q*`.
    pub fn to_rotation_matrix(&self) -> Mat3 {
        let Self { w, x, y, z } = *self;
        [
            [
                1.0 - 2.0 * (y * y + z * z),
                2.0 * (x * y - w * z),
                2.0 * (x * z + w * y),
            ],
            [
                2.0 * (x * y + w * z),
                1.0 - 2.0 * (x * x + z * z),
                2.0 * (y * z - w * x),
            ],
            [
                2.0 * (x * z - w * y),
                2.0 * (y * z + w * x),
                1.0 - 2.0 * (x * x + y * y),
            ],
        ]
    }

    /// The Hamilton product `self · other`: the rotation that applies `other`
    /// first, then `self` (`(a·b) v = a (b v)`). The result is renormalised
    /// and sign-canonical. Also available as the `*` operator.
    pub fn multiply(&self, other: &Quat) -> Quat {
        let (a, b) = (self, other);
        Self::normalised(
            a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z,
            a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
            a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x,
            a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w,
        )
    }

    /// The conjugate `(w, -x, -y, -z)`, made sign-canonical; for a unit
    /// quaternion it is the inverse rotation.
    pub fn conjugate(&self) -> Quat {
        Self::canonical(self.w, -self.x, -self.y, -self.z)
    }

    /// The inverse rotation (same as [`conjugate`](Self::conjugate)).
    pub fn inverse(&self) -> Quat {
        self.conjugate()
    }

    /// Rotate a vector: `q v q*`.
    pub fn rotate(&self, v: [f64; 3]) -> [f64; 3] {
        // v' = v + 2w (u × v) + 2 u × (u × v), u = vector part.
        let u = self.vector();
        let uv = cross(u, v);
        let uuv = cross(u, uv);
        [
            v[0] + 2.0 * (self.w * uv[0] + uuv[0]),
            v[1] + 2.0 * (self.w * uv[1] + uuv[1]),
            v[2] + 2.0 * (self.w * uv[2] + uuv[2]),
        ]
    }

    /// The rotation angle in radians, in `[0, π]`.
    pub fn angle(&self) -> f64 {
        2.0 * norm(self.vector()).atan2(self.w.abs())
    }

    /// The angle in radians (in `[0, π]`) of the rotation taking `self` to
    /// `other`, i.e. the geodesic distance on SO(3). Accurate for small
    /// angles too (uses `atan2`, not `acos`).
    pub fn angle_to(&self, other: &Quat) -> f64 {
        self.conjugate().multiply(other).angle()
    }

    /// Spherical linear interpolation along the shorter arc: `s = 0` gives
    /// `self`, `s = 1` gives `other`; values outside `[0, 1]` extrapolate.
    /// The rotation angle from `self` grows linearly with `s`.
    ///
    /// `s` must be finite; a non-finite `s` returns `self`.
    pub fn slerp(&self, other: &Quat, s: f64) -> Quat {
        if !s.is_finite() {
            return *self;
        }
        let mut b = other.to_array();
        let a = self.to_array();
        let mut d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
        if d < 0.0 {
            b = b.map(|c| -c);
            d = -d;
        }
        let (ka, kb) = if d > SLERP_LINEAR_THRESHOLD {
            (1.0 - s, s)
        } else {
            let theta = d.min(1.0).acos();
            let sin_theta = theta.sin();
            (
                ((1.0 - s) * theta).sin() / sin_theta,
                (s * theta).sin() / sin_theta,
            )
        };
        Self::normalised(
            ka * a[0] + kb * b[0],
            ka * a[1] + kb * b[1],
            ka * a[2] + kb * b[2],
            ka * a[3] + kb * b[3],
        )
    }
}

impl std::ops::Mul for Quat {
    type Output = Quat;
    /// [`Quat::multiply`].
    fn mul(self, rhs: Quat) -> Quat {
        self.multiply(&rhs)
    }
}

// ---------------------------------------------------------------------------
// Pose
// ---------------------------------------------------------------------------

/// A rigid transform in SE(3), used as a camera pose that maps **world to
/// camera**: `x_cam = R x_world + t`.
///
/// `rotation` is the world-to-camera rotation `R`; `translation` is `t`, the
/// world origin expressed in the camera frame (not the camera position; see
/// [`camera_center`](Self::camera_center)). The camera frame is x right,
/// y down, z forward.
///
/// The same type also serves as a general rigid transform (e.g. the result
/// of [`inverse`](Self::inverse), which maps camera to world).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// World-to-camera rotation `R`.
    pub rotation: Quat,
    /// Translation `t` (the world origin in camera coordinates).
    pub translation: [f64; 3],
}

impl Pose {
    /// The identity transform (camera at the world origin, axes aligned).
    pub const fn identity() -> Self {
        Self {
            rotation: Quat::IDENTITY,
            translation: [0.0; 3],
        }
    }

    /// A pose from its rotation and translation.
    pub const fn new(rotation: Quat, translation: [f64; 3]) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    /// A pose from a world-to-camera rotation matrix and translation
    /// (`x_cam = R x_world + t`; COLMAP, OpenCV `solvePnP`).
    ///
    /// Errors with [`Error::InvalidArgument`] when `r` is not a rotation or
    /// `t` is not finite.
    pub fn from_rt(r: &Mat3, t: [f64; 3]) -> Result<Self> {
        check_finite3(t, "Pose::from_rt translation")?;
        Ok(Self::new(Quat::from_rotation_matrix(r)?, t))
    }

    /// A pose from a world-to-camera rotation matrix and the camera centre
    /// `C` in world coordinates (`t = -R C`).
    ///
    /// Errors with [`Error::InvalidArgument`] when `r` is not a rotation or
    /// `c` is not finite.
    pub fn from_camera_center(r: &Mat3, c: [f64; 3]) -> Result<Self> {
        check_finite3(c, "Pose::from_camera_center centre")?;
        let q = Quat::from_rotation_matrix(r)?;
        Ok(Self::from_rotation_and_center(q, c))
    }

    /// A pose from a world-to-camera rotation and the camera centre `C` in
    /// world coordinates (`t = -R C`).
    pub fn from_rotation_and_center(rotation: Quat, c: [f64; 3]) -> Self {
        Self::new(rotation, neg(rotation.rotate(c)))
    }

    /// A pose from a world-to-camera rotation vector (axis-angle, radians)
    /// and translation `t`, as stored by OpenSfM shots (`rotation`,
    /// `translation` in `reconstruction.json`).
    ///
    /// Errors when a component is not finite.
    pub fn from_axis_angle(rotation: [f64; 3], t: [f64; 3]) -> Result<Self> {
        check_finite3(t, "Pose::from_axis_angle translation")?;
        Ok(Self::new(Quat::from_axis_angle(rotation)?, t))
    }

    /// A camera pose from named Euler angles (see [`EulerConvention`]) and
    /// the camera centre in the (z-up) world frame.
    ///
    /// Errors with [`Error::InvalidArgument`] when an angle or the centre is
    /// not finite.
    pub fn from_euler(angles: &EulerConvention, center: [f64; 3]) -> Result<Self> {
        check_finite3(center, "Pose::from_euler centre")?;
        Ok(Self::from_rotation_and_center(
            angles.world_to_camera()?,
            center,
        ))
    }

    /// The world-to-camera rotation vector (axis-angle, radians), as OpenSfM
    /// stores it.
    pub fn axis_angle(&self) -> [f64; 3] {
        self.rotation.to_axis_angle()
    }

    /// The world-to-camera rotation matrix `R`.
    pub fn rotation_matrix(&self) -> Mat3 {
        self.rotation.to_rotation_matrix()
    }

    /// The camera centre in world coordinates, `C = -Rᵀ t`.
    pub fn camera_center(&self) -> [f64; 3] {
        neg(self.rotation.conjugate().rotate(self.translation))
    }

    /// The optical axis (camera +z) as a unit vector in world coordinates,
    /// `Rᵀ (0, 0, 1)`.
    pub fn viewing_direction(&self) -> [f64; 3] {
        self.rotation.conjugate().rotate([0.0, 0.0, 1.0])
    }

    /// A world point in camera coordinates: `R x + t`.
    pub fn transform_point(&self, x: [f64; 3]) -> [f64; 3] {
        add(self.rotation.rotate(x), self.translation)
    }

    /// A world direction (free vector) in camera coordinates: `R v`.
    pub fn transform_vector(&self, v: [f64; 3]) -> [f64; 3] {
        self.rotation.rotate(v)
    }

    /// The inverse transform (camera to world): `x_world = Rᵀ x_cam - Rᵀ t`.
    pub fn inverse(&self) -> Pose {
        let ri = self.rotation.conjugate();
        Pose::new(ri, neg(ri.rotate(self.translation)))
    }

    /// Composition `self ∘ other`: the transform that applies `other` first,
    /// then `self` (`a.compose(&b).transform_point(x) ==
    /// a.transform_point(b.transform_point(x))`). In matrix form
    /// `T_a · T_b`. E.g. `cam_from_world = cam_from_rig.compose(&rig_from_world)`.
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose::new(
            self.rotation.multiply(&other.rotation),
            add(self.rotation.rotate(other.translation), self.translation),
        )
    }

    /// The pose of `self` relative to `other`: `self ∘ other⁻¹`, the
    /// transform from camera `other`'s frame to camera `self`'s frame, so
    /// that `a.relative_to(&b).compose(&b) == a`.
    pub fn relative_to(&self, other: &Pose) -> Pose {
        self.compose(&other.inverse())
    }

    /// The 4 x 4 homogeneous matrix `[[R, t], [0, 0, 0, 1]]`.
    pub fn to_matrix4(&self) -> Mat4 {
        let r = self.rotation_matrix();
        let t = self.translation;
        [
            [r[0][0], r[0][1], r[0][2], t[0]],
            [r[1][0], r[1][1], r[1][2], t[1]],
            [r[2][0], r[2][1], r[2][2], t[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }

    /// A pose from a 4 x 4 homogeneous matrix `[[R, t], [0, 0, 0, 1]]`.
    ///
    /// Errors with [`Error::InvalidArgument`] when the upper-left block is
    /// not a rotation, the last row is not `[0, 0, 0, 1]` (within
    /// [`HOMOGENEOUS_ROW_TOLERANCE`]) or an entry is not finite.
    pub fn from_matrix4(m: &Mat4) -> Result<Self> {
        check_last_row(m, "Pose::from_matrix4")?;
        let (r, t) = split4(m);
        Self::from_rt(&r, t)
    }

    /// Interpolate between two poses: the rotation by [`Quat::slerp`], the
    /// **camera centre** linearly (`C = (1-s) C_self + s C_other`), then
    /// `t = -R C`. Interpolating centres rather than translations keeps the
    /// camera on the straight segment between the two positions. `s = 0`
    /// gives `self`, `s = 1` gives `other`.
    pub fn interpolate(&self, other: &Pose, s: f64) -> Pose {
        let q = self.rotation.slerp(&other.rotation, s);
        let (ca, cb) = (self.camera_center(), other.camera_center());
        let c = [
            ca[0] + s * (cb[0] - ca[0]),
            ca[1] + s * (cb[1] - ca[1]),
            ca[2] + s * (cb[2] - ca[2]),
        ];
        Pose::from_rotation_and_center(q, c)
    }
}

fn check_finite3(v: [f64; 3], what: &str) -> Result<()> {
    if v.iter().all(|c| c.is_finite()) {
        Ok(())
    } else {
        Err(Error::invalid(format!("{what} {v:?} is not finite")))
    }
}

fn check_last_row(m: &Mat4, what: &str) -> Result<()> {
    if !m.iter().flatten().all(|v| v.is_finite()) {
        return Err(Error::invalid(format!(
            "{what}: matrix has non-finite entries"
        )));
    }
    let last = m[3];
    let dev = last[0]
        .abs()
        .max(last[1].abs())
        .max(last[2].abs())
        .max((last[3] - 1.0).abs());
    if dev > HOMOGENEOUS_ROW_TOLERANCE {
        return Err(Error::invalid(format!(
            "{what}: last row {last:?} is not [0, 0, 0, 1]"
        )));
    }
    Ok(())
}

fn split4(m: &Mat4) -> (Mat3, [f64; 3]) {
    (
        [
            [m[0][0], m[0][1], m[0][2]],
            [m[1][0], m[1][1], m[1][2]],
            [m[2][0], m[2][1], m[2][2]],
        ],
        [m[0][3], m[1][3], m[2][3]],
    )
}

// ---------------------------------------------------------------------------
// Euler conventions
// ---------------------------------------------------------------------------

/// Which named Euler convention (without angles); selects the decomposition
/// of [`EulerConvention::from_world_to_camera`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EulerKind {
    /// [`EulerConvention::GtaUav`].
    GtaUav,
    /// [`EulerConvention::OmegaPhiKappa`].
    OmegaPhiKappa,
    /// [`EulerConvention::YawPitchRoll`].
    YawPitchRoll,
}

/// Named Euler-angle camera orientations, in **degrees**, each converted to
/// and from the world-to-camera rotation of a [`Pose`] (CV camera frame:
/// x right, y down, z forward) in a z-up world (x east, y north, z up).
///
/// Notation: `Rx`, `Ry`, `Rz` are right-handed active rotations about the
/// world axes. Each convention has a *native* body frame and a native
/// rotation `R_native` (body to native world, [`native_matrix`](Self::native_matrix));
/// the CV camera-to-world rotation is `W · R_native · B`, where `B` maps CV
/// camera axes to body axes and `W` maps the native world to our z-up world.
///
/// Decomposition ([`from_world_to_camera`](Self::from_world_to_camera))
/// returns the first and last angle in `(-180, 180]` and the middle one in
/// `[-90, 90]`. At gimbal lock (middle angle ±90°, `|cos| <`
/// [`GIMBAL_LOCK_EPS`]) only a sum or difference of the other two is
/// defined: the innermost angle (`rot_x`, `kappa`, `roll`) is set to 0 and
/// the outer one carries the whole rotation. Note that a DJI nadir shot
/// (`pitch = -90`) is exactly such a lock: it decomposes to `roll = 0` with
/// the image rotation in `yaw`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EulerConvention {
    /// GTA-UAV camera angles (`cam_roll` → `rot_x`, `cam_pitch` → `rot_y`,
    /// `cam_yaw` → `rot_z` in the published JSON; see `spec-dataset.md` §2).
    ///
    /// World: the GTA game frame, x east, y north, z up (same as ours).
    /// Body frame `G` at `rot = (0, 0, 0)`: the camera looks horizontally
    /// along world **+y** (north), image right = world +x, image up =
    /// world +z; i.e. `G = (x: right, y: forward, z: up)`.
    ///
    /// `R_native = Rz(rot_z) · Ry(rot_y) · Rx(rot_x)` maps `G` to the
    /// world: extrinsic rotations about the fixed world axes x, then y, then
    /// z (equivalently intrinsic z, y', x''). So `rot_x` pitches the
    /// camera (negative = down), `rot_y` rolls it about its horizontal
    /// forward axis before pitching, `rot_z` turns it counter-clockwise seen
    /// from above (GTA heading: +90 = west).
    ///
    /// `rot = (-90, 0, 0)` is a nadir camera: it looks along world −z with
    /// image up = world +y (north) and image right = world +x (east), so its
    /// ground footprint is the rectangle `W = 2h tan(hfov/2)` along x by
    /// `L = 2h tan(vfov/2)` along y, as in the dataset formula. Raising
    /// `rot_x` towards 0 tilts the view forward (towards +y before `rot_z`),
    /// the direction of the formula's offset `D = h tan(|rot_x + 90|)`.
    /// (The formula drops the sign of the tilt; this convention does not.)
    GtaUav {
        /// Pitch about the body x axis, degrees (−90 = nadir).
        rot_x: f64,
        /// Roll about the body y (forward) axis, degrees.
        rot_y: f64,
        /// Heading about world z (up), counter-clockwise, degrees.
        rot_z: f64,
    },
    /// Photogrammetric omega, phi, kappa (Pix4D, UAV-VisLoc, most
    /// aerial-triangulation software).
    ///
    /// World: the projected mapping frame, x east, y north, z up.
    /// Body ("photo") frame `P`: x right, y up (towards the image top),
    /// z backward, so the camera looks along **−z**.
    ///
    /// `R_native = Rx(omega) · Ry(phi) · Rz(kappa)` maps `P` to the world
    /// (Pix4D's definition; its inverse formulas are `omega = atan2(-R12,
    /// R22)`, `phi = asin(R02)`, `kappa = atan2(-R01, R00)`).
    /// `omega = phi = kappa = 0` looks straight down with the image top
    /// towards north; `kappa` then turns the image counter-clockwise seen
    /// from above.
    OmegaPhiKappa {
        /// Rotation about world x, degrees.
        omega: f64,
        /// Rotation about the once-rotated y axis, degrees.
        phi: f64,
        /// Rotation about the twice-rotated z axis, degrees.
        kappa: f64,
    },
    /// DJI flight / gimbal attitude (XMP `GimbalYawDegree`,
    /// `GimbalPitchDegree`, `GimbalRollDegree`, or the flight tags) in a
    /// local ENU world.
    ///
    /// Native world: NED (x north, y east, z down); body frame `F`: x
    /// forward (optical axis), y right, z down (image down).
    /// `R_native = Rz(yaw) · Ry(pitch) · Rx(roll)` maps `F` to NED
    /// (aerospace z-y'-x'' order).
    ///
    /// `yaw` is the heading clockwise from north (90 = east), `pitch` is 0
    /// for a horizontal view and −90 for nadir (positive = up), `roll`
    /// turns the camera about its optical axis, positive when its right side
    /// dips (clockwise as seen from behind the camera). `yaw 0, pitch -90` looks down with image top = north;
    /// `yaw 90, pitch 0` looks east.
    YawPitchRoll {
        /// Heading, clockwise from north, degrees.
        yaw: f64,
        /// Elevation of the optical axis, degrees (−90 = nadir).
        pitch: f64,
        /// Roll about the optical axis, degrees.
        roll: f64,
    },
}

/// CV camera axes in the GTA body frame G (columns: x_cv, y_cv, z_cv).
const CV_TO_GTA: Mat3 = [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]];
/// CV camera axes in the photo frame P (x right, y up, z back).
const CV_TO_PHOTO: Mat3 = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]];
/// CV camera axes in the flight body frame F (x forward, y right, z down).
const CV_TO_FLIGHT: Mat3 = [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
/// NED to ENU (its own inverse).
const NED_TO_ENU: Mat3 = [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]];
const IDENTITY3: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

/// Wrap degrees into `(-180, 180]`.
fn wrap_deg(a: f64) -> f64 {
    let mut r = a % 360.0;
    if r > 180.0 {
        r -= 360.0;
    } else if r <= -180.0 {
        r += 360.0;
    }
    r + 0.0
}

/// Decompose `R = Rz(c) Ry(b) Rx(a)`; returns `(a, b, c)` in radians.
fn decompose_zyx(r: &Mat3) -> (f64, f64, f64) {
    let cb = r[0][0].hypot(r[1][0]);
    let b = (-r[2][0]).atan2(cb);
    if cb > GIMBAL_LOCK_EPS {
        let c = r[1][0].atan2(r[0][0]);
        let (sc, cc) = c.sin_cos();
        // Row 1 of Rz(-c) R is (0, cos a, -sin a).
        let a = (sc * r[0][2] - cc * r[1][2]).atan2(cc * r[1][1] - sc * r[0][1]);
        (a, b, c)
    } else {
        // Lock: a = 0, R = Rz(c) Ry(b), column 1 = (-sin c, cos c, 0).
        (0.0, b, (-r[0][1]).atan2(r[1][1]))
    }
}

/// Decompose `R = Rx(a) Ry(b) Rz(c)`; returns `(a, b, c)` in radians.
fn decompose_xyz(r: &Mat3) -> (f64, f64, f64) {
    let cb = r[1][2].hypot(r[2][2]);
    let b = r[0][2].atan2(cb);
    if cb > GIMBAL_LOCK_EPS {
        let a = (-r[1][2]).atan2(r[2][2]);
        let (sa, ca) = a.sin_cos();
        // Row 1 of Rx(-a) R is (sin c, cos c, 0).
        let c = (ca * r[1][0] + sa * r[2][0]).atan2(ca * r[1][1] + sa * r[2][1]);
        (a, b, c)
    } else {
        // Lock: c = 0, R = Rx(a) Ry(b), column 1 = (0, cos a, sin a).
        (r[2][1].atan2(r[1][1]), b, 0.0)
    }
}

impl EulerConvention {
    /// Which convention this is.
    pub fn kind(&self) -> EulerKind {
        match self {
            Self::GtaUav { .. } => EulerKind::GtaUav,
            Self::OmegaPhiKappa { .. } => EulerKind::OmegaPhiKappa,
            Self::YawPitchRoll { .. } => EulerKind::YawPitchRoll,
        }
    }

    /// The three angles in degrees, in the order of the variant's fields
    /// (`[rot_x, rot_y, rot_z]`, `[omega, phi, kappa]`, `[yaw, pitch, roll]`).
    pub fn angles(&self) -> [f64; 3] {
        match *self {
            Self::GtaUav {
                rot_x,
                rot_y,
                rot_z,
            } => [rot_x, rot_y, rot_z],
            Self::OmegaPhiKappa { omega, phi, kappa } => [omega, phi, kappa],
            Self::YawPitchRoll { yaw, pitch, roll } => [yaw, pitch, roll],
        }
    }

    /// The convention's own rotation matrix from its native body frame to
    /// its native world frame (see the variant docs): `Rz·Ry·Rx` for
    /// [`GtaUav`](Self::GtaUav) (body G → game world),
    /// `Rx·Ry·Rz` for [`OmegaPhiKappa`](Self::OmegaPhiKappa) (photo frame →
    /// map), `Rz·Ry·Rx` for [`YawPitchRoll`](Self::YawPitchRoll) (flight
    /// body → **NED**).
    pub fn native_matrix(&self) -> Mat3 {
        match *self {
            Self::GtaUav {
                rot_x,
                rot_y,
                rot_z,
            } => mat_mul(
                &mat_rot_z(rot_z.to_radians()),
                &mat_mul(
                    &mat_rot_y(rot_y.to_radians()),
                    &mat_rot_x(rot_x.to_radians()),
                ),
            ),
            Self::OmegaPhiKappa { omega, phi, kappa } => mat_mul(
                &mat_rot_x(omega.to_radians()),
                &mat_mul(&mat_rot_y(phi.to_radians()), &mat_rot_z(kappa.to_radians())),
            ),
            Self::YawPitchRoll { yaw, pitch, roll } => mat_mul(
                &mat_rot_z(yaw.to_radians()),
                &mat_mul(
                    &mat_rot_y(pitch.to_radians()),
                    &mat_rot_x(roll.to_radians()),
                ),
            ),
        }
    }

    /// `(W, B)` of the class docs for a kind.
    fn frames(kind: EulerKind) -> (&'static Mat3, &'static Mat3) {
        match kind {
            EulerKind::GtaUav => (&IDENTITY3, &CV_TO_GTA),
            EulerKind::OmegaPhiKappa => (&IDENTITY3, &CV_TO_PHOTO),
            EulerKind::YawPitchRoll => (&NED_TO_ENU, &CV_TO_FLIGHT),
        }
    }

    /// The camera-to-world rotation matrix (CV camera frame to the z-up
    /// world); its columns are the camera's right, down and forward axes in
    /// world coordinates.
    pub fn camera_to_world_matrix(&self) -> Mat3 {
        let (w, b) = Self::frames(self.kind());
        mat_mul(w, &mat_mul(&self.native_matrix(), b))
    }

    /// The camera-to-world rotation as a quaternion.
    ///
    /// Errors with [`Error::InvalidArgument`] when an angle is not finite.
    pub fn camera_to_world(&self) -> Result<Quat> {
        let a = self.angles();
        if !a.iter().all(|v| v.is_finite()) {
            return Err(Error::invalid(format!(
                "{:?} angles {a:?} must be finite",
                self.kind()
            )));
        }
        Ok(Quat::from_rotation_matrix_unchecked(
            &self.camera_to_world_matrix(),
        ))
    }

    /// The world-to-camera rotation (the `rotation` of a [`Pose`]).
    ///
    /// Errors with [`Error::InvalidArgument`] when an angle is not finite.
    pub fn world_to_camera(&self) -> Result<Quat> {
        Ok(self.camera_to_world()?.conjugate())
    }

    /// Decompose a camera-to-world rotation into the angles of `kind`.
    pub fn from_camera_to_world(kind: EulerKind, camera_to_world: &Quat) -> Self {
        let (w, b) = Self::frames(kind);
        // R_native = Wᵀ · R_c2w · Bᵀ.
        let native = mat_mul(
            &transpose(w),
            &mat_mul(&camera_to_world.to_rotation_matrix(), &transpose(b)),
        );
        match kind {
            EulerKind::GtaUav => {
                let (a, b, c) = decompose_zyx(&native);
                Self::GtaUav {
                    rot_x: wrap_deg(a.to_degrees()),
                    rot_y: wrap_deg(b.to_degrees()),
                    rot_z: wrap_deg(c.to_degrees()),
                }
            }
            EulerKind::OmegaPhiKappa => {
                let (a, b, c) = decompose_xyz(&native);
                Self::OmegaPhiKappa {
                    omega: wrap_deg(a.to_degrees()),
                    phi: wrap_deg(b.to_degrees()),
                    kappa: wrap_deg(c.to_degrees()),
                }
            }
            EulerKind::YawPitchRoll => {
                let (a, b, c) = decompose_zyx(&native);
                Self::YawPitchRoll {
                    yaw: wrap_deg(c.to_degrees()),
                    pitch: wrap_deg(b.to_degrees()),
                    roll: wrap_deg(a.to_degrees()),
                }
            }
        }
    }

    /// Decompose a world-to-camera rotation (a [`Pose`]'s `rotation`) into
    /// the angles of `kind`.
    pub fn from_world_to_camera(kind: EulerKind, world_to_camera: &Quat) -> Self {
        Self::from_camera_to_world(kind, &world_to_camera.conjugate())
    }

    /// The angles of `kind` of a pose's orientation.
    pub fn from_pose(kind: EulerKind, pose: &Pose) -> Self {
        Self::from_world_to_camera(kind, &pose.rotation)
    }
}

// ---------------------------------------------------------------------------
// Sim3
// ---------------------------------------------------------------------------

/// A similarity transform `y = s R x + t` with scale `s > 0`, e.g. the
/// alignment of a reconstruction to a geographic frame.
///
/// Fields are private so that `s` stays positive and finite; construct with
/// [`new`](Self::new) and read with the accessors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sim3 {
    scale: f64,
    rotation: Quat,
    translation: [f64; 3],
}

impl Default for Sim3 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Sim3 {
    /// The identity (`s = 1`, `R = I`, `t = 0`).
    pub const fn identity() -> Self {
        Self {
            scale: 1.0,
            rotation: Quat::IDENTITY,
            translation: [0.0; 3],
        }
    }

    /// `y = scale · rotation · x + translation`.
    ///
    /// Errors with [`Error::InvalidArgument`] unless `scale` is finite and
    /// positive and `translation` is finite.
    pub fn new(scale: f64, rotation: Quat, translation: [f64; 3]) -> Result<Self> {
        if !(scale.is_finite() && scale > 0.0) {
            return Err(Error::invalid(format!(
                "Sim3 scale must be finite and positive, got {scale}"
            )));
        }
        check_finite3(translation, "Sim3 translation")?;
        Ok(Self {
            scale,
            rotation,
            translation,
        })
    }

    /// The rigid transform of a pose as a similarity with `s = 1`.
    pub fn from_pose(pose: &Pose) -> Self {
        Self {
            scale: 1.0,
            rotation: pose.rotation,
            translation: pose.translation,
        }
    }

    /// The scale `s`.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// The rotation `R`.
    pub fn rotation(&self) -> Quat {
        self.rotation
    }

    /// The translation `t`.
    pub fn translation(&self) -> [f64; 3] {
        self.translation
    }

    /// `s R x + t`.
    pub fn transform_point(&self, x: [f64; 3]) -> [f64; 3] {
        add(
            scale3(self.scale, self.rotation.rotate(x)),
            self.translation,
        )
    }

    /// Composition `self ∘ other` (apply `other` first, then `self`):
    /// `(s₁ s₂, R₁ R₂, s₁ R₁ t₂ + t₁)`.
    pub fn compose(&self, other: &Sim3) -> Sim3 {
        Sim3 {
            scale: self.scale * other.scale,
            rotation: self.rotation.multiply(&other.rotation),
            translation: add(
                scale3(self.scale, self.rotation.rotate(other.translation)),
                self.translation,
            ),
        }
    }

    /// The inverse `x = (1/s) Rᵀ (y - t)`: `(1/s, Rᵀ, -(1/s) Rᵀ t)`.
    pub fn inverse(&self) -> Sim3 {
        let ri = self.rotation.conjugate();
        let si = 1.0 / self.scale;
        Sim3 {
            scale: si,
            rotation: ri,
            translation: neg(scale3(si, ri.rotate(self.translation))),
        }
    }

    /// The same camera expressed in the target frame of this similarity:
    /// if `self` maps frame A to frame B and `pose` is a world(A)-to-camera
    /// pose, the result is the world(B)-to-camera pose of the same camera
    /// (centre `S(C)`, rotation `R_pose · Rᵀ`). The camera frame keeps its
    /// metric size, so depths scale by `s`.
    pub fn transform_pose(&self, pose: &Pose) -> Pose {
        let c = self.transform_point(pose.camera_center());
        let q = pose.rotation.multiply(&self.rotation.conjugate());
        Pose::from_rotation_and_center(q, c)
    }

    /// The 4 x 4 homogeneous matrix `[[s R, t], [0, 0, 0, 1]]`.
    pub fn to_matrix4(&self) -> Mat4 {
        let r = self.rotation.to_rotation_matrix();
        let (s, t) = (self.scale, self.translation);
        [
            [s * r[0][0], s * r[0][1], s * r[0][2], t[0]],
            [s * r[1][0], s * r[1][1], s * r[1][2], t[1]],
            [s * r[2][0], s * r[2][1], s * r[2][2], t[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }

    /// A similarity from a 4 x 4 homogeneous matrix `[[A, t], [0, 0, 0, 1]]`
    /// with `A = s R`: `s = cbrt(det A)`, `R = A / s`.
    ///
    /// Errors with [`Error::InvalidArgument`] when `det A <= 0`, `A / s` is
    /// not a rotation (within [`ROTATION_TOLERANCE`]), the last row is not
    /// `[0, 0, 0, 1]` or an entry is not finite.
    pub fn from_matrix4(m: &Mat4) -> Result<Self> {
        check_last_row(m, "Sim3::from_matrix4")?;
        let (a, t) = split4(m);
        let det = det3(&a);
        if det.is_nan() || det <= 0.0 {
            return Err(Error::invalid(format!(
                "Sim3::from_matrix4: determinant of the linear part is {det}, must be positive"
            )));
        }
        let s = det.cbrt();
        let r = a.map(|row| row.map(|v| v / s));
        check_rotation(&r, "Sim3::from_matrix4 (linear part / scale)")?;
        Self::new(s, Quat::from_rotation_matrix_unchecked(&r), t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use proptest::test_runner::{Config as ProptestConfig, RngSeed};

    const TOL: f64 = 1e-12;

    fn cfg(cases: u32) -> ProptestConfig {
        ProptestConfig {
            cases,
            rng_seed: RngSeed::Fixed(0x05ee_d9e0),
            failure_persistence: None,
            ..ProptestConfig::default()
        }
    }

    fn mat_close(a: &Mat3, b: &Mat3, tol: f64) -> bool {
        a.iter()
            .flatten()
            .zip(b.iter().flatten())
            .all(|(x, y)| (x - y).abs() <= tol)
    }

    fn vec_close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
        (0..3).all(|i| (a[i] - b[i]).abs() <= tol * (1.0 + a[i].abs().max(b[i].abs())))
    }

    fn is_canonical(q: &Quat) -> bool {
        let n = q.to_array().iter().map(|c| c * c).sum::<f64>().sqrt();
        let sign_ok = if q.w != 0.0 {
            q.w > 0.0
        } else if q.x != 0.0 {
            q.x > 0.0
        } else if q.y != 0.0 {
            q.y > 0.0
        } else {
            q.z > 0.0
        };
        (n - 1.0).abs() < 1e-14 && sign_ok
    }

    fn arb_quat() -> impl Strategy<Value = Quat> {
        (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0)
            .prop_filter("non-degenerate", |(w, x, y, z)| {
                w * w + x * x + y * y + z * z > 1e-2
            })
            .prop_map(|(w, x, y, z)| Quat::new(w, x, y, z).unwrap())
    }

    fn arb_vec(r: f64) -> impl Strategy<Value = [f64; 3]> {
        [-r..r, -r..r, -r..r]
    }

    fn arb_pose() -> impl Strategy<Value = Pose> {
        (arb_quat(), arb_vec(1000.0)).prop_map(|(q, t)| Pose::new(q, t))
    }

    fn pose_close(a: &Pose, b: &Pose, tol: f64) -> bool {
        a.rotation.angle_to(&b.rotation) <= tol && vec_close(a.translation, b.translation, tol)
    }

    // ---- Quat ----

    #[test]
    fn canonical_sign_and_zero_w() {
        let q = Quat::new(-1.0, 0.0, 0.0, 0.0).unwrap();
        assert_eq!(q.to_array(), [1.0, 0.0, 0.0, 0.0]);
        let q = Quat::new(0.0, 0.0, -3.0, 4.0).unwrap();
        assert_eq!(q.to_array(), [0.0, 0.0, 0.6, -0.8]);
        let q = Quat::new(0.0, -0.0, 0.0, -2.0).unwrap();
        assert_eq!(q.to_array(), [0.0, 0.0, 0.0, 1.0]);
        assert!(q.w.is_sign_positive() && q.x.is_sign_positive());
        assert!(Quat::new(0.0, 0.0, 0.0, 0.0).is_err());
        assert!(Quat::new(f64::NAN, 1.0, 0.0, 0.0).is_err());
        assert!(Quat::new(f64::INFINITY, 1.0, 0.0, 0.0).is_err());
    }

    proptest! {
        #![proptest_config(cfg(256))]
        /// A quaternion read back with `from_unit_exact` is the same value
        /// bit for bit, through JSON too (serde_json writes f64s that parse
        /// back exactly); `new` need not be.
        #[test]
        fn from_unit_exact_round_trips_bit_for_bit(q in arb_quat()) {
            let a = q.to_array();
            let json = serde_json::to_string(&a).unwrap();
            let b: [f64; 4] = serde_json::from_str(&json).unwrap();
            let r = Quat::from_unit_exact(b[0], b[1], b[2], b[3]).unwrap();
            prop_assert_eq!(r.to_array().map(f64::to_bits), a.map(f64::to_bits));
        }
    }

    #[test]
    fn from_unit_exact_refuses_non_unit_and_fixes_the_sign() {
        assert!(Quat::from_unit_exact(0.5, 0.5, 0.5, 0.5).is_ok());
        assert!(Quat::from_unit_exact(1.0 + 1e-9, 0.0, 0.0, 0.0).is_err());
        assert!(Quat::from_unit_exact(2.0, 0.0, 0.0, 0.0).is_err());
        assert!(Quat::from_unit_exact(f64::NAN, 0.0, 0.0, 0.0).is_err());
        let q = Quat::from_unit_exact(-0.6, 0.0, 0.0, 0.8).unwrap();
        assert_eq!(q.to_array(), [0.6, 0.0, 0.0, -0.8]);
    }

    #[test]
    fn known_rotations() {
        // 90 degrees about z maps x to y.
        let q = Quat::from_axis_and_angle([0.0, 0.0, 2.0], std::f64::consts::FRAC_PI_2).unwrap();
        assert!(vec_close(q.rotate([1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], TOL));
        let m = q.to_rotation_matrix();
        assert!(mat_close(&m, &mat_rot_z(std::f64::consts::FRAC_PI_2), TOL));
        let half = std::f64::consts::FRAC_1_SQRT_2;
        assert!((q.w - half).abs() < TOL && (q.z - half).abs() < TOL);
        // Axis-angle vector of the same rotation.
        let v = q.to_axis_angle();
        assert!(vec_close(v, [0.0, 0.0, std::f64::consts::FRAC_PI_2], TOL));
        assert!((q.angle() - std::f64::consts::FRAC_PI_2).abs() < TOL);
    }

    #[test]
    fn shepperd_handles_all_pivots() {
        // Rotations by π about each axis and about a diagonal: trace = -1,
        // the naive formula divides by ~0.
        for axis in [
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
            [1.0, 1.0, 0.0],
            [1.0, -2.0, 3.0],
        ] {
            for angle in [std::f64::consts::PI, 3.0, 0.0, 1e-9, 1.0] {
                let q = Quat::from_axis_and_angle(axis, angle).unwrap();
                let q2 = Quat::from_rotation_matrix(&q.to_rotation_matrix()).unwrap();
                assert!(q.angle_to(&q2) < 1e-12, "axis {axis:?} angle {angle}");
                assert!(is_canonical(&q2));
            }
        }
    }

    #[test]
    fn rejects_non_rotations() {
        let reflection = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]];
        assert!(matches!(
            Quat::from_rotation_matrix(&reflection),
            Err(Error::InvalidArgument(_))
        ));
        let scaled = [[2.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]];
        assert!(Quat::from_rotation_matrix(&scaled).is_err());
        let nan = [[f64::NAN, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        assert!(Quat::from_rotation_matrix(&nan).is_err());
        assert!(Pose::from_rt(&scaled, [0.0; 3]).is_err());
        assert!(Pose::from_camera_center(&reflection, [0.0; 3]).is_err());
        assert!(Pose::from_rt(&IDENTITY3, [f64::NAN, 0.0, 0.0]).is_err());
        // A matrix printed to 6 digits passes.
        let r = Quat::from_axis_and_angle([1.0, 2.0, 3.0], 0.7)
            .unwrap()
            .to_rotation_matrix();
        let rounded = r.map(|row| row.map(|v| (v * 1e6).round() / 1e6));
        assert!(Quat::from_rotation_matrix(&rounded).is_ok());
    }

    #[test]
    fn nearest_rotation_projects() {
        let q = Quat::from_axis_and_angle([1.0, 2.0, 3.0], 0.7).unwrap();
        let mut m = q.to_rotation_matrix();
        m[0][1] += 1e-3;
        m[2][2] *= 1.01;
        assert!(Quat::from_rotation_matrix(&m).is_err());
        let qn = Quat::from_matrix_nearest(&m).unwrap();
        assert!(qn.angle_to(&q) < 2e-3);
        let exact = Quat::from_matrix_nearest(&q.to_rotation_matrix()).unwrap();
        assert!(exact.angle_to(&q) < 1e-12);
        let reflection = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]];
        assert!(Quat::from_matrix_nearest(&reflection).is_err());
    }

    #[test]
    fn small_angle_axis_angle() {
        for theta in [0.0, 1e-300, 1e-12, 1e-9, 1e-7, 1e-3] {
            let v = [theta * 0.6, 0.0, -theta * 0.8];
            let q = Quat::from_axis_angle(v).unwrap();
            let back = q.to_axis_angle();
            assert!(
                (0..3).all(|i| (back[i] - v[i]).abs() <= 1e-15 * theta.max(1e-300) + 1e-300),
                "{theta}: {back:?}"
            );
        }
        assert!(Quat::from_axis_angle([f64::NAN, 0.0, 0.0]).is_err());
        assert!(Quat::from_axis_angle([1e300, 1e300, 1e300]).is_err());
        let bad = EulerConvention::YawPitchRoll {
            yaw: f64::NAN,
            pitch: 0.0,
            roll: 0.0,
        };
        assert!(bad.world_to_camera().is_err());
        assert!(Pose::from_euler(&bad, [0.0; 3]).is_err());
        let ok = EulerConvention::GtaUav {
            rot_x: -90.0,
            rot_y: 0.0,
            rot_z: 0.0,
        };
        assert!(Pose::from_euler(&ok, [f64::INFINITY, 0.0, 0.0]).is_err());
        // A non-finite slerp parameter returns the start.
        let q = Quat::from_axis_and_angle([0.0, 1.0, 0.0], 0.3).unwrap();
        assert_eq!(q.slerp(&Quat::IDENTITY, f64::NAN), q);
    }

    #[test]
    fn slerp_endpoints_and_midpoint() {
        let a = Quat::from_axis_and_angle([0.0, 0.0, 1.0], 0.2).unwrap();
        let b = Quat::from_axis_and_angle([0.0, 0.0, 1.0], 1.4).unwrap();
        assert!(a.slerp(&b, 0.0).angle_to(&a) < TOL);
        assert!(a.slerp(&b, 1.0).angle_to(&b) < TOL);
        let mid = a.slerp(&b, 0.5);
        let expect = Quat::from_axis_and_angle([0.0, 0.0, 1.0], 0.8).unwrap();
        assert!(mid.angle_to(&expect) < TOL);
        // Shorter arc across the sign boundary: 170° and -170° about z are
        // 20° apart; the midpoint is 180°.
        let c = Quat::from_axis_and_angle([0.0, 0.0, 1.0], 170f64.to_radians()).unwrap();
        let d = Quat::from_axis_and_angle([0.0, 0.0, 1.0], -170f64.to_radians()).unwrap();
        let m = c.slerp(&d, 0.5);
        assert!((m.angle() - std::f64::consts::PI).abs() < 1e-12);
        assert!(is_canonical(&m));
        // Identical inputs.
        assert!(a.slerp(&a, 0.3).angle_to(&a) < TOL);
    }

    proptest! {
        #![proptest_config(cfg(2000))]

        #[test]
        fn quat_canonical_everywhere(a in arb_quat(), b in arb_quat(), v in arb_vec(4.0), s in -0.5f64..1.5) {
            prop_assert!(is_canonical(&a));
            prop_assert!(is_canonical(&a.multiply(&b)));
            prop_assert!(is_canonical(&(a * b)));
            prop_assert!(is_canonical(&a.conjugate()));
            prop_assert!(is_canonical(&a.slerp(&b, s)));
            prop_assert!(is_canonical(&Quat::from_axis_angle(v).unwrap()));
            let m = Quat::from_rotation_matrix(&a.to_rotation_matrix()).unwrap();
            prop_assert!(is_canonical(&m));
            // Canonical form is unique: the same rotation gives the same numbers.
            prop_assert!(a.to_array().iter().zip(m.to_array()).all(|(x, y)| (x - y).abs() < 1e-12));
            let neg = Quat::new(-a.w, -a.x, -a.y, -a.z).unwrap();
            prop_assert!(neg.to_array().iter().zip(a.to_array()).all(|(x, y)| (x - y).abs() < 1e-15));
        }

        #[test]
        fn quat_algebra(a in arb_quat(), b in arb_quat(), v in arb_vec(10.0)) {
            // Product composes rotations.
            let lhs = a.multiply(&b).rotate(v);
            let rhs = a.rotate(b.rotate(v));
            prop_assert!(vec_close(lhs, rhs, 1e-12));
            // Matrix agrees with rotate.
            prop_assert!(vec_close(mat_vec(&a.to_rotation_matrix(), v), a.rotate(v), 1e-12));
            // Inverse.
            prop_assert!(a.multiply(&a.inverse()).angle() < 1e-7);
            prop_assert!(vec_close(a.inverse().rotate(a.rotate(v)), v, 1e-12));
            // Axis-angle round trip.
            let aa = a.to_axis_angle();
            prop_assert!(norm(aa) <= std::f64::consts::PI + 1e-12);
            prop_assert!(Quat::from_axis_angle(aa).unwrap().angle_to(&a) < 1e-12);
            // angle_to is symmetric and consistent with the relative rotation.
            prop_assert!((a.angle_to(&b) - b.angle_to(&a)).abs() < 1e-12);
        }

        #[test]
        fn slerp_is_geodesic(a in arb_quat(), b in arb_quat(), s in 0.0f64..1.0) {
            let total = a.angle_to(&b);
            let m = a.slerp(&b, s);
            prop_assert!((a.angle_to(&m) - s * total).abs() < 1e-9);
            prop_assert!((m.angle_to(&b) - (1.0 - s) * total).abs() < 1e-9);
        }

        #[test]
        fn pose_identities(a in arb_pose(), b in arb_pose(), c in arb_pose(), x in arb_vec(100.0)) {
            // Inverse.
            prop_assert!(pose_close(&a.compose(&a.inverse()), &Pose::identity(), 1e-9));
            prop_assert!(pose_close(&a.inverse().compose(&a), &Pose::identity(), 1e-9));
            prop_assert!(pose_close(&a.inverse().inverse(), &a, 1e-12));
            // Composition order: apply b first.
            let ab = a.compose(&b);
            prop_assert!(vec_close(ab.transform_point(x), a.transform_point(b.transform_point(x)), 1e-10));
            // Associativity.
            prop_assert!(pose_close(&a.compose(&b).compose(&c), &a.compose(&b.compose(&c)), 1e-9));
            // (ab)^-1 = b^-1 a^-1.
            prop_assert!(pose_close(&ab.inverse(), &b.inverse().compose(&a.inverse()), 1e-9));
            // relative_to.
            prop_assert!(pose_close(&a.relative_to(&b).compose(&b), &a, 1e-9));
            // Centre maps to camera origin.
            prop_assert!(vec_close(a.transform_point(a.camera_center()), [0.0; 3], 1e-9));
            // Matrix round trips and matrix product equals composition.
            let back = Pose::from_matrix4(&a.to_matrix4()).unwrap();
            prop_assert!(pose_close(&back, &a, 1e-12));
            let (ma, mb) = (a.to_matrix4(), b.to_matrix4());
            let mut mab = [[0.0; 4]; 4];
            for (i, row) in mab.iter_mut().enumerate() {
                for (j, v) in row.iter_mut().enumerate() {
                    *v = (0..4).map(|k| ma[i][k] * mb[k][j]).sum();
                }
            }
            prop_assert!(pose_close(&Pose::from_matrix4(&mab).unwrap(), &ab, 1e-9));
            // Constructors agree.
            let r = a.rotation_matrix();
            prop_assert!(pose_close(&Pose::from_rt(&r, a.translation).unwrap(), &a, 1e-12));
            prop_assert!(pose_close(&Pose::from_camera_center(&r, a.camera_center()).unwrap(), &a, 1e-9));
            prop_assert!(pose_close(&Pose::from_axis_angle(a.axis_angle(), a.translation).unwrap(), &a, 1e-12));
            prop_assert!(is_canonical(&ab.rotation));
        }

        #[test]
        fn pose_interpolation(a in arb_pose(), b in arb_pose(), s in 0.0f64..1.0) {
            prop_assert!(pose_close(&a.interpolate(&b, 0.0), &a, 1e-9));
            prop_assert!(pose_close(&a.interpolate(&b, 1.0), &b, 1e-9));
            let m = a.interpolate(&b, s);
            let (ca, cb, cm) = (a.camera_center(), b.camera_center(), m.camera_center());
            for k in 0..3 {
                prop_assert!((cm[k] - (ca[k] + s * (cb[k] - ca[k]))).abs() < 1e-8);
            }
            prop_assert!((a.rotation.angle_to(&m.rotation) - s * a.rotation.angle_to(&b.rotation)).abs() < 1e-9);
        }

        #[test]
        fn sim3_identities(q in arb_quat(), q2 in arb_quat(), ls in -3.0f64..3.0, ls2 in -3.0f64..3.0,
                           t in arb_vec(100.0), t2 in arb_vec(100.0), x in arb_vec(100.0), p in arb_pose()) {
            let s = Sim3::new(ls.exp(), q, t).unwrap();
            let s2 = Sim3::new(ls2.exp(), q2, t2).unwrap();
            let y = s.transform_point(x);
            prop_assert!(vec_close(s.inverse().transform_point(y), x, 1e-9));
            let id = s.compose(&s.inverse());
            prop_assert!((id.scale() - 1.0).abs() < 1e-12 && id.rotation().angle() < 1e-7);
            prop_assert!(vec_close(id.translation(), [0.0; 3], 1e-9));
            prop_assert!(vec_close(s.compose(&s2).transform_point(x), s.transform_point(s2.transform_point(x)), 1e-9));
            let back = Sim3::from_matrix4(&s.to_matrix4()).unwrap();
            prop_assert!((back.scale() - s.scale()).abs() < 1e-12 * s.scale());
            prop_assert!(back.rotation().angle_to(&s.rotation()) < 1e-9);
            prop_assert!(vec_close(back.translation(), t, 1e-12));
            prop_assert!(is_canonical(&s.compose(&s2).rotation()));
            // from_pose agrees with the pose.
            prop_assert!(vec_close(Sim3::from_pose(&p).transform_point(x), p.transform_point(x), 1e-12));
            // transform_pose: the moved camera sees S(X) where it saw X, at s times the depth.
            let moved = s.transform_pose(&p);
            let before = p.transform_point(x);
            let after = moved.transform_point(s.transform_point(x));
            prop_assert!(vec_close(after, scale3(s.scale(), before), 1e-8));
        }
    }

    #[test]
    fn sim3_rejects_bad_input() {
        assert!(Sim3::new(0.0, Quat::IDENTITY, [0.0; 3]).is_err());
        assert!(Sim3::new(-1.0, Quat::IDENTITY, [0.0; 3]).is_err());
        assert!(Sim3::new(f64::NAN, Quat::IDENTITY, [0.0; 3]).is_err());
        let mut m = Sim3::identity().to_matrix4();
        m[2][2] = -1.0;
        assert!(Sim3::from_matrix4(&m).is_err());
        let mut m = Sim3::identity().to_matrix4();
        m[0][0] = 2.0; // anisotropic scale
        assert!(Sim3::from_matrix4(&m).is_err());
        let mut m = Sim3::identity().to_matrix4();
        m[3][0] = 0.5;
        assert!(Sim3::from_matrix4(&m).is_err());
        assert!(Pose::from_matrix4(&m).is_err());
        // A known scale.
        let mut m = Sim3::identity().to_matrix4();
        for (i, row) in m.iter_mut().take(3).enumerate() {
            row[i] = 2.5;
        }
        assert_eq!(Sim3::from_matrix4(&m).unwrap().scale(), 2.5);
    }

    // ---- Euler conventions ----

    /// World direction of a camera axis (CV frame) for a camera orientation.
    fn cam_axis_in_world(e: &EulerConvention, axis: [f64; 3]) -> [f64; 3] {
        e.world_to_camera().unwrap().conjugate().rotate(axis)
    }

    const FWD: [f64; 3] = [0.0, 0.0, 1.0];
    const IMAGE_UP: [f64; 3] = [0.0, -1.0, 0.0];
    const IMAGE_RIGHT: [f64; 3] = [1.0, 0.0, 0.0];

    #[test]
    fn dji_known_cases() {
        let nadir = EulerConvention::YawPitchRoll {
            yaw: 0.0,
            pitch: -90.0,
            roll: 0.0,
        };
        assert!(vec_close(
            cam_axis_in_world(&nadir, FWD),
            [0.0, 0.0, -1.0],
            TOL
        ));
        assert!(vec_close(
            cam_axis_in_world(&nadir, IMAGE_UP),
            [0.0, 1.0, 0.0],
            TOL
        ));
        assert!(vec_close(
            cam_axis_in_world(&nadir, IMAGE_RIGHT),
            [1.0, 0.0, 0.0],
            TOL
        ));
        let east = EulerConvention::YawPitchRoll {
            yaw: 90.0,
            pitch: 0.0,
            roll: 0.0,
        };
        assert!(vec_close(
            cam_axis_in_world(&east, FWD),
            [1.0, 0.0, 0.0],
            TOL
        ));
        assert!(vec_close(
            cam_axis_in_world(&east, IMAGE_UP),
            [0.0, 0.0, 1.0],
            TOL
        ));
        assert!(vec_close(
            cam_axis_in_world(&east, IMAGE_RIGHT),
            [0.0, -1.0, 0.0],
            TOL
        ));
        // Heading 90 at nadir: image top towards east.
        let nadir_east = EulerConvention::YawPitchRoll {
            yaw: 90.0,
            pitch: -90.0,
            roll: 0.0,
        };
        assert!(vec_close(
            cam_axis_in_world(&nadir_east, IMAGE_UP),
            [1.0, 0.0, 0.0],
            TOL
        ));
        // Positive pitch looks up; positive roll puts the image right side down.
        let up = EulerConvention::YawPitchRoll {
            yaw: 0.0,
            pitch: 30.0,
            roll: 0.0,
        };
        assert!(cam_axis_in_world(&up, FWD)[2] > 0.4);
        let rolled = EulerConvention::YawPitchRoll {
            yaw: 0.0,
            pitch: 0.0,
            roll: 10.0,
        };
        assert!(cam_axis_in_world(&rolled, IMAGE_RIGHT)[2] < -0.1);
        // Nadir decomposes at gimbal lock with roll 0 and yaw preserved.
        let back = EulerConvention::from_world_to_camera(
            EulerKind::YawPitchRoll,
            &nadir_east.world_to_camera().unwrap(),
        );
        let [y, p, r] = back.angles();
        assert!(
            (y - 90.0).abs() < 1e-9 && (p + 90.0).abs() < 1e-9 && r == 0.0,
            "{back:?}"
        );
    }

    #[test]
    fn omega_phi_kappa_known_cases() {
        let zero = EulerConvention::OmegaPhiKappa {
            omega: 0.0,
            phi: 0.0,
            kappa: 0.0,
        };
        assert!(vec_close(
            cam_axis_in_world(&zero, FWD),
            [0.0, 0.0, -1.0],
            TOL
        ));
        assert!(vec_close(
            cam_axis_in_world(&zero, IMAGE_UP),
            [0.0, 1.0, 0.0],
            TOL
        ));
        assert!(vec_close(
            cam_axis_in_world(&zero, IMAGE_RIGHT),
            [1.0, 0.0, 0.0],
            TOL
        ));
        // kappa 90: image top turns counter-clockwise to west.
        let k90 = EulerConvention::OmegaPhiKappa {
            omega: 0.0,
            phi: 0.0,
            kappa: 90.0,
        };
        assert!(vec_close(
            cam_axis_in_world(&k90, IMAGE_UP),
            [-1.0, 0.0, 0.0],
            TOL
        ));
        // Pix4D's inverse formulas on the native matrix.
        let e = EulerConvention::OmegaPhiKappa {
            omega: 12.0,
            phi: -7.0,
            kappa: 133.0,
        };
        let r = e.native_matrix();
        assert!(((-r[1][2]).atan2(r[2][2]).to_degrees() - 12.0).abs() < 1e-10);
        assert!((r[0][2].asin().to_degrees() + 7.0).abs() < 1e-10);
        assert!(((-r[0][1]).atan2(r[0][0]).to_degrees() - 133.0).abs() < 1e-10);
        // The same nadir camera in DJI angles (yaw 0 pitch -90) is the OPK zero.
        let dji = EulerConvention::YawPitchRoll {
            yaw: 0.0,
            pitch: -90.0,
            roll: 0.0,
        };
        assert!(
            dji.world_to_camera()
                .unwrap()
                .angle_to(&zero.world_to_camera().unwrap())
                < 1e-12
        );
    }

    #[test]
    fn gta_known_cases() {
        let nadir = EulerConvention::GtaUav {
            rot_x: -90.0,
            rot_y: 0.0,
            rot_z: 0.0,
        };
        assert!(vec_close(
            cam_axis_in_world(&nadir, FWD),
            [0.0, 0.0, -1.0],
            TOL
        ));
        assert!(vec_close(
            cam_axis_in_world(&nadir, IMAGE_UP),
            [0.0, 1.0, 0.0],
            TOL
        ));
        assert!(vec_close(
            cam_axis_in_world(&nadir, IMAGE_RIGHT),
            [1.0, 0.0, 0.0],
            TOL
        ));
        let level = EulerConvention::GtaUav {
            rot_x: 0.0,
            rot_y: 0.0,
            rot_z: 0.0,
        };
        assert!(vec_close(
            cam_axis_in_world(&level, FWD),
            [0.0, 1.0, 0.0],
            TOL
        ));
        assert!(vec_close(
            cam_axis_in_world(&level, IMAGE_UP),
            [0.0, 0.0, 1.0],
            TOL
        ));
        // Heading +90 turns the level view to the west.
        let west = EulerConvention::GtaUav {
            rot_x: 0.0,
            rot_y: 0.0,
            rot_z: 90.0,
        };
        assert!(vec_close(
            cam_axis_in_world(&west, FWD),
            [-1.0, 0.0, 0.0],
            TOL
        ));
        // Tilted 30 degrees from nadir looks forward (+y) and down.
        let tilted = EulerConvention::GtaUav {
            rot_x: -60.0,
            rot_y: 0.0,
            rot_z: 0.0,
        };
        let f = cam_axis_in_world(&tilted, FWD);
        let s = 30f64.to_radians().sin();
        let c = 30f64.to_radians().cos();
        assert!(vec_close(f, [0.0, s, -c], TOL));
        // Same camera as OPK zero and as DJI nadir.
        let opk = EulerConvention::OmegaPhiKappa {
            omega: 0.0,
            phi: 0.0,
            kappa: 0.0,
        };
        assert!(
            nadir
                .world_to_camera()
                .unwrap()
                .angle_to(&opk.world_to_camera().unwrap())
                < 1e-12
        );
        // Native matrix is the spec's Rz·Ry·Rx.
        let e = EulerConvention::GtaUav {
            rot_x: -70.0,
            rot_y: 5.0,
            rot_z: 40.0,
        };
        let spec = mat_mul(
            &mat_rot_z(40f64.to_radians()),
            &mat_mul(
                &mat_rot_y(5f64.to_radians()),
                &mat_rot_x(-70f64.to_radians()),
            ),
        );
        assert!(mat_close(&e.native_matrix(), &spec, TOL));
        // Pose from angles puts the camera at the given centre.
        let p = Pose::from_euler(&e, [10.0, 20.0, 300.0]).unwrap();
        assert!(vec_close(p.camera_center(), [10.0, 20.0, 300.0], 1e-12));
        let back = EulerConvention::from_pose(EulerKind::GtaUav, &p);
        let [a, b, c] = back.angles();
        assert!((a + 70.0).abs() < 1e-9 && (b - 5.0).abs() < 1e-9 && (c - 40.0).abs() < 1e-9);
    }

    fn make(kind: EulerKind, a: [f64; 3]) -> EulerConvention {
        match kind {
            EulerKind::GtaUav => EulerConvention::GtaUav {
                rot_x: a[0],
                rot_y: a[1],
                rot_z: a[2],
            },
            EulerKind::OmegaPhiKappa => EulerConvention::OmegaPhiKappa {
                omega: a[0],
                phi: a[1],
                kappa: a[2],
            },
            EulerKind::YawPitchRoll => EulerConvention::YawPitchRoll {
                yaw: a[0],
                pitch: a[1],
                roll: a[2],
            },
        }
    }

    fn angle_diff_deg(a: f64, b: f64) -> f64 {
        wrap_deg(a - b).abs()
    }

    const KINDS: [EulerKind; 3] = [
        EulerKind::GtaUav,
        EulerKind::OmegaPhiKappa,
        EulerKind::YawPitchRoll,
    ];

    proptest! {
        #![proptest_config(cfg(3000))]

        #[test]
        fn euler_rotation_round_trip(q in arb_quat()) {
            // rotation -> angles -> rotation, for any rotation (including
            // near gimbal lock, where the lock rule applies).
            for kind in KINDS {
                let e = EulerConvention::from_world_to_camera(kind, &q);
                prop_assert_eq!(e.kind(), kind);
                let m = e.angles()[1];
                prop_assert!((-90.0..=90.0).contains(&m));
                for a in e.angles() {
                    prop_assert!(a > -180.0 && a <= 180.0);
                }
                let back = e.world_to_camera().unwrap();
                prop_assert!(back.angle_to(&q) < 1e-9, "{:?}: {}", kind, back.angle_to(&q));
                prop_assert!(is_canonical(&back));
            }
        }

        #[test]
        fn euler_angle_round_trip(a in -179.9f64..180.0, b in -89.0f64..89.0, c in -179.9f64..180.0) {
            // angles -> rotation -> angles, away from gimbal lock.
            for kind in KINDS {
                let angles = match kind {
                    EulerKind::YawPitchRoll => [c, b, a],
                    _ => [a, b, c],
                };
                let e = make(kind, angles);
                let back = EulerConvention::from_world_to_camera(kind, &e.world_to_camera().unwrap());
                for (x, y) in angles.iter().zip(back.angles()) {
                    prop_assert!(angle_diff_deg(*x, y) < 1e-7, "{:?} {:?} -> {:?}", kind, angles, back);
                }
            }
        }

        #[test]
        fn euler_gimbal_lock_round_trip(a in -180.0f64..180.0, c in -180.0f64..180.0, up in proptest::bool::ANY) {
            let b = if up { 90.0 } else { -90.0 };
            for kind in KINDS {
                let e = make(kind, [a, b, c]);
                let q = e.world_to_camera().unwrap();
                let back = EulerConvention::from_world_to_camera(kind, &q);
                prop_assert!(back.world_to_camera().unwrap().angle_to(&q) < 1e-9);
                let inner = match kind {
                    EulerKind::GtaUav => back.angles()[0],
                    EulerKind::OmegaPhiKappa => back.angles()[2],
                    EulerKind::YawPitchRoll => back.angles()[2],
                };
                prop_assert_eq!(inner, 0.0);
            }
        }
    }
}

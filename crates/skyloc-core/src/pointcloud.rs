//! Point clouds: one type for every source (LiDAR, photogrammetry, depth
//! maps, simulation).
//!
//! Coordinates are kept exactly as the file gives them, after applying any
//! scale/offset the format defines (LAS), in `f64` so that projected
//! coordinates (UTM, state plane) keep millimetre precision. The frame is the
//! file's: [`PointCloud::crs`] records it when the file says. The readers and
//! writers (PLY, PCD, LAS/LAZ, XYZ, NPY) are in `skyloc-io`.

use crate::crs::Crs;
use serde::{Deserialize, Serialize};

/// Axis-aligned bounds of a set of points.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Bounds {
    /// Smallest x, y, z.
    pub min: [f64; 3],
    /// Largest x, y, z.
    pub max: [f64; 3],
}

impl Bounds {
    /// Bounds of `points`, or `None` when there are no finite points.
    pub fn of(points: &[[f64; 3]]) -> Option<Self> {
        let mut min = [f64::INFINITY; 3];
        let mut max = [f64::NEG_INFINITY; 3];
        let mut any = false;
        for p in points {
            if p.iter().all(|v| v.is_finite()) {
                any = true;
                for k in 0..3 {
                    min[k] = min[k].min(p[k]);
                    max[k] = max[k].max(p[k]);
                }
            }
        }
        any.then_some(Self { min, max })
    }

    /// Extent along each axis.
    pub fn size(&self) -> [f64; 3] {
        [
            self.max[0] - self.min[0],
            self.max[1] - self.min[1],
            self.max[2] - self.min[2],
        ]
    }
}

/// A point cloud: positions plus optional per-point attributes.
///
/// Every present attribute vector has exactly `positions.len()` entries
/// (checked by [`PointCloud::validate`]).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PointCloud {
    /// Point positions (x, y, z) in the cloud's frame.
    pub positions: Vec<[f64; 3]>,
    /// Colours, 16-bit per channel (0..=65535). 8-bit sources are scaled by
    /// 257 so that `c8 = c16 / 257` round-trips exactly.
    pub colors: Option<Vec<[u16; 3]>>,
    /// Intensity / reflectance as stored by the source (LAS: 0..=65535).
    pub intensity: Option<Vec<f32>>,
    /// Unit surface normals.
    pub normals: Option<Vec<[f32; 3]>>,
    /// Classification codes (ASPRS LAS classes where the source is LAS).
    pub classification: Option<Vec<u8>>,
    /// The coordinate reference system, when the file states one.
    pub crs: Option<Crs>,
}

impl PointCloud {
    /// A cloud with positions only.
    pub fn from_positions(positions: Vec<[f64; 3]>) -> Self {
        Self {
            positions,
            ..Self::default()
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// True when the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Bounds of the finite points.
    pub fn bounds(&self) -> Option<Bounds> {
        Bounds::of(&self.positions)
    }

    /// Check that every attribute has one entry per point.
    pub fn validate(&self) -> crate::Result<()> {
        let n = self.len();
        let check = |name: &str, len: Option<usize>| match len {
            Some(l) if l != n => Err(crate::Error::invalid(format!(
                "point cloud attribute `{name}` has {l} entries for {n} points"
            ))),
            _ => Ok(()),
        };
        check("colors", self.colors.as_ref().map(Vec::len))?;
        check("intensity", self.intensity.as_ref().map(Vec::len))?;
        check("normals", self.normals.as_ref().map(Vec::len))?;
        check("classification", self.classification.as_ref().map(Vec::len))?;
        Ok(())
    }

    /// Convert an 8-bit colour channel to the 16-bit scale used here.
    pub fn color8_to_16(c: u8) -> u16 {
        u16::from(c) * COLOR8_TO_16
    }

    /// Convert a 16-bit colour channel to 8 bits (exact inverse of
    /// [`PointCloud::color8_to_16`], rounding otherwise).
    pub fn color16_to_8(c: u16) -> u8 {
        ((u32::from(c) + u32::from(COLOR8_TO_16 / 2)) / u32::from(COLOR8_TO_16)) as u8
    }
}

/// 65535 / 255: the factor between 8- and 16-bit colour channels.
pub const COLOR8_TO_16: u16 = 257;

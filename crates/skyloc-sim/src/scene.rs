//! The scene contract: anything that can answer "what colour, how high and
//! what land cover is the ground here", on demand, for any window.
//!
//! Scenes are sampled on north-up grids snapped to multiples of the
//! requested ground sample distance (GSD), so that two requests at the same
//! GSD sample the same points and the result is deterministic. Map frame: x
//! east, y north, z up, metres.

use crate::{Error, Result};
use skyloc_core::crs::Crs;
use skyloc_core::raster::GeoTransform;

/// Land-cover classes of the per-pixel labels (value = class index).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum LandCover {
    /// No data (outside the scene, or a real scene without labels).
    Unknown = 0,
    /// Grass, meadow, lawn.
    Grass = 1,
    /// Cultivated field (often repetitive stripes).
    Field = 2,
    /// Forest or dense trees.
    Forest = 3,
    /// Water (lake, river, sea).
    Water = 4,
    /// Paved road.
    Road = 5,
    /// Building roof.
    Building = 6,
    /// Bare soil, sand, gravel.
    Bare = 7,
    /// Paved non-road surface (parking, plaza).
    Paved = 8,
}

impl LandCover {
    /// Every class, by value.
    pub const ALL: [LandCover; 9] = [
        LandCover::Unknown,
        LandCover::Grass,
        LandCover::Field,
        LandCover::Forest,
        LandCover::Water,
        LandCover::Road,
        LandCover::Building,
        LandCover::Bare,
        LandCover::Paved,
    ];

    /// Lower-case English name, used in captions and label tables.
    pub fn name(self) -> &'static str {
        match self {
            LandCover::Unknown => "unknown",
            LandCover::Grass => "grass",
            LandCover::Field => "field",
            LandCover::Forest => "forest",
            LandCover::Water => "water",
            LandCover::Road => "road",
            LandCover::Building => "building",
            LandCover::Bare => "bare ground",
            LandCover::Paved => "paved area",
        }
    }

    /// The class of a label value (`Unknown` for values out of range).
    pub fn from_value(v: u8) -> Self {
        Self::ALL
            .get(usize::from(v))
            .copied()
            .unwrap_or(LandCover::Unknown)
    }
}

/// What a scene covers.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneInfo {
    /// A short name (`"procedural seed 7"`, the ortho's file stem).
    pub name: String,
    /// South-west corner of the extent, map frame.
    pub min: [f64; 2],
    /// North-east corner of the extent, map frame.
    pub max: [f64; 2],
    /// The native ground sample distance, metres per pixel.
    pub gsd: f64,
    /// Lower and upper bound of the elevation over the extent, metres.
    pub height_range: (f64, f64),
    /// The map CRS, when georeferenced.
    pub crs: Option<Crs>,
    /// Whether [`SceneWindow::labels`] carries real labels.
    pub has_labels: bool,
}

impl SceneInfo {
    /// Whether `(x, y)` is inside the extent.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.min[0] && x <= self.max[0] && y >= self.min[1] && y <= self.max[1]
    }
}

/// A scene sampled on a north-up grid: pixel `(col, row)` has its centre at
/// `(origin[0] + (col + 0.5) gsd, origin[1] - (row + 0.5) gsd)`.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneWindow {
    /// Map coordinates of the grid's top-left corner (west, north).
    pub origin: [f64; 2],
    /// Pixel size, metres.
    pub gsd: f64,
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Colour per pixel, row-major (black outside the scene).
    pub rgb: Vec<[u8; 3]>,
    /// Elevation per pixel, metres; NaN outside the scene or where unknown.
    pub elevation: Vec<f32>,
    /// Land-cover class per pixel ([`LandCover`] values), when known.
    pub labels: Option<Vec<u8>>,
}

impl SceneWindow {
    /// The snapped grid covering `[min, max]` at `gsd`: returns
    /// `(origin, width, height)`. Errors on a non-positive GSD, an empty or
    /// non-finite window, or one above `max_pixels`.
    pub fn grid(
        min: [f64; 2],
        max: [f64; 2],
        gsd: f64,
        max_pixels: usize,
    ) -> Result<([f64; 2], usize, usize)> {
        if !(gsd.is_finite() && gsd > 0.0) {
            return Err(Error::params(format!("gsd {gsd} must be positive")));
        }
        if !(min.iter().chain(&max).all(|v| v.is_finite()) && max[0] > min[0] && max[1] > min[1]) {
            return Err(Error::params(format!("empty window {min:?}..{max:?}")));
        }
        let c0 = (min[0] / gsd).floor();
        let c1 = (max[0] / gsd).ceil();
        let r0 = (max[1] / gsd).ceil();
        let r1 = (min[1] / gsd).floor();
        let (w, h) = (c1 - c0, r0 - r1);
        if w * h > max_pixels as f64 {
            return Err(Error::params(format!(
                "window of {w} x {h} px exceeds the limit of {max_pixels} px"
            )));
        }
        Ok(([c0 * gsd, r0 * gsd], w as usize, h as usize))
    }

    /// The grid's GDAL geotransform.
    pub fn geo(&self) -> GeoTransform {
        GeoTransform::north_up(self.origin[0], self.origin[1], self.gsd, self.gsd)
    }

    /// Map coordinates of the centre of pixel `(col, row)`.
    pub fn pixel_center(&self, col: usize, row: usize) -> [f64; 2] {
        [
            self.origin[0] + (col as f64 + 0.5) * self.gsd,
            self.origin[1] - (row as f64 + 0.5) * self.gsd,
        ]
    }

    /// Bilinear elevation at map `(x, y)`; `None` outside the grid or next
    /// to a NaN cell.
    pub fn elevation_at(&self, x: f64, y: f64) -> Option<f64> {
        let u = (x - self.origin[0]) / self.gsd - 0.5;
        let v = (self.origin[1] - y) / self.gsd - 0.5;
        if !(u >= 0.0 && v >= 0.0) {
            return None;
        }
        let (c, r) = (u.floor() as usize, v.floor() as usize);
        if c + 1 >= self.width || r + 1 >= self.height {
            return None;
        }
        let (fu, fv) = (u - c as f64, v - r as f64);
        let at = |cc: usize, rr: usize| self.elevation.get(rr * self.width + cc).copied();
        let z00 = f64::from(at(c, r)?);
        let z10 = f64::from(at(c + 1, r)?);
        let z01 = f64::from(at(c, r + 1)?);
        let z11 = f64::from(at(c + 1, r + 1)?);
        let z = (z00 * (1.0 - fu) + z10 * fu) * (1.0 - fv) + (z01 * (1.0 - fu) + z11 * fu) * fv;
        z.is_finite().then_some(z)
    }
}

/// A scene: colour, elevation and labels on demand. Implementations must be
/// deterministic (same request, same bytes) and safe to call from several
/// threads.
pub trait Scene: Send + Sync + std::fmt::Debug {
    /// The extent, native GSD, height range and CRS.
    fn info(&self) -> &SceneInfo;

    /// Samples the snapped grid of [`SceneWindow::grid`] covering
    /// `[min, max]` at `gsd` (pixel centres). Outside the extent: black,
    /// NaN elevation, label `Unknown`.
    fn window(&self, min: [f64; 2], max: [f64; 2], gsd: f64) -> Result<SceneWindow>;

    /// Ground elevation at one map point, `None` outside the scene or where
    /// unknown.
    fn height_at(&self, x: f64, y: f64) -> Option<f64>;
}

/// Default limit on the pixels of one window (a 16k x 16k grid).
pub const MAX_WINDOW_PIXELS: usize = 1 << 28;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_is_snapped_and_covers_the_request() {
        let (o, w, h) = SceneWindow::grid([1.2, -3.7], [10.1, 4.2], 0.5, 1 << 20).unwrap();
        assert_eq!(o, [1.0, 4.5]);
        assert_eq!((w, h), (19, 17));
        assert!(o[0] + w as f64 * 0.5 >= 10.1 && o[1] - h as f64 * 0.5 <= -3.7);
        assert!(SceneWindow::grid([0.0, 0.0], [1e6, 1e6], 0.1, 1 << 20).is_err());
        assert!(SceneWindow::grid([0.0, 0.0], [1.0, 1.0], 0.0, 1 << 20).is_err());
    }

    #[test]
    fn bilinear_elevation() {
        let w = SceneWindow {
            origin: [0.0, 2.0],
            gsd: 1.0,
            width: 2,
            height: 2,
            rgb: vec![[0; 3]; 4],
            elevation: vec![0.0, 1.0, 2.0, 3.0],
            labels: None,
        };
        // Centres: (0.5,1.5)=0 (1.5,1.5)=1 (0.5,0.5)=2 (1.5,0.5)=3.
        let z = w.elevation_at(1.0, 1.0).unwrap();
        assert!((z - 1.5).abs() < 1e-12);
        assert!(w.elevation_at(0.2, 1.0).is_none());
        assert_eq!(LandCover::from_value(6), LandCover::Building);
        assert_eq!(LandCover::from_value(200), LandCover::Unknown);
    }
}

//! Rasters: images and float grids (DSM, DTM, orthophotos) with their
//! georeference.
//!
//! Pixel convention: pixel `(col, row)` covers the square from corner
//! `(col, row)` to `(col + 1, row + 1)` in pixel coordinates, so its centre is
//! at `(col + 0.5, row + 0.5)`; row 0 is the top (north-up maps have a
//! negative `dy_row`). [`GeoTransform`] maps pixel coordinates to map
//! coordinates (GDAL's affine convention, "PixelIsArea"). GeoTIFFs tagged
//! "PixelIsPoint" are shifted by half a pixel on reading so that this
//! convention holds for every raster.

use crate::crs::Crs;
use crate::elevation::ElevationModel;
use serde::{Deserialize, Serialize};

/// Affine map from pixel coordinates `(col, row)` to map coordinates:
/// `x = x0 + dx_col*col + dx_row*row`, `y = y0 + dy_col*col + dy_row*row`
/// (GDAL's geotransform order).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GeoTransform {
    /// `[x0, dx_col, dx_row, y0, dy_col, dy_row]`.
    pub coeffs: [f64; 6],
}

impl GeoTransform {
    /// A north-up transform: top-left corner `(x0, y0)`, pixel size
    /// `(sx, sy)` with `sy > 0` meaning rows go south.
    pub fn north_up(x0: f64, y0: f64, sx: f64, sy: f64) -> Self {
        Self {
            coeffs: [x0, sx, 0.0, y0, 0.0, -sy],
        }
    }

    /// Map coordinates of pixel coordinates `(col, row)` (corner convention).
    pub fn pixel_to_map(&self, col: f64, row: f64) -> [f64; 2] {
        let [x0, a, b, y0, c, d] = self.coeffs;
        [x0 + a * col + b * row, y0 + c * col + d * row]
    }

    /// Pixel coordinates of map coordinates, or `None` when the transform is
    /// singular.
    pub fn map_to_pixel(&self, x: f64, y: f64) -> Option<[f64; 2]> {
        let [x0, a, b, y0, c, d] = self.coeffs;
        let det = a * d - b * c;
        if det == 0.0 || !det.is_finite() {
            return None;
        }
        let (dx, dy) = (x - x0, y - y0);
        Some([(d * dx - b * dy) / det, (a * dy - c * dx) / det])
    }

    /// Ground size of one pixel along columns and rows (always positive).
    pub fn pixel_size(&self) -> [f64; 2] {
        let [_, a, b, _, c, d] = self.coeffs;
        [a.hypot(c), b.hypot(d)]
    }

    /// Map-frame bounds `(min, max)` of a `width` x `height` raster.
    pub fn bounds(&self, width: usize, height: usize) -> ([f64; 2], [f64; 2]) {
        let (w, h) = (width as f64, height as f64);
        let corners = [
            self.pixel_to_map(0.0, 0.0),
            self.pixel_to_map(w, 0.0),
            self.pixel_to_map(0.0, h),
            self.pixel_to_map(w, h),
        ];
        let mut min = [f64::INFINITY; 2];
        let mut max = [f64::NEG_INFINITY; 2];
        for c in corners {
            for k in 0..2 {
                min[k] = min[k].min(c[k]);
                max[k] = max[k].max(c[k]);
            }
        }
        (min, max)
    }
}

/// A raster of samples of type `T`, row-major with interleaved bands:
/// sample `b` of pixel `(col, row)` is `data[(row * width + col) * bands + b]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Raster<T> {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Samples per pixel.
    pub bands: usize,
    /// The samples.
    pub data: Vec<T>,
    /// Pixel-to-map transform, when the file is georeferenced.
    pub geo: Option<GeoTransform>,
    /// Coordinate reference system, when the file states one.
    pub crs: Option<Crs>,
    /// The value that marks "no data", when the file declares one.
    pub nodata: Option<f64>,
}

impl<T: Copy> Raster<T> {
    /// Sample `band` of pixel `(col, row)`, or `None` outside the raster.
    pub fn get(&self, col: usize, row: usize, band: usize) -> Option<T> {
        if col >= self.width || row >= self.height || band >= self.bands {
            return None;
        }
        self.data
            .get((row * self.width + col) * self.bands + band)
            .copied()
    }
}

impl<T: Copy> Raster<T> {
    /// A raster without georeference; `data` must hold
    /// `width * height * bands` samples.
    pub fn new(width: usize, height: usize, bands: usize, data: Vec<T>) -> crate::Result<Self> {
        let expected = width
            .checked_mul(height)
            .and_then(|n| n.checked_mul(bands))
            .ok_or_else(|| crate::Error::invalid("raster size overflows"))?;
        if data.len() != expected {
            return Err(crate::Error::invalid(format!(
                "a {width} x {height} x {bands} raster needs {expected} samples, got {}",
                data.len()
            )));
        }
        Ok(Self {
            width,
            height,
            bands,
            data,
            geo: None,
            crs: None,
            nodata: None,
        })
    }

    /// Map coordinates of pixel coordinates `(col, row)` (corner
    /// convention), or `None` when the raster is not georeferenced.
    pub fn pixel_to_map(&self, col: f64, row: f64) -> Option<[f64; 2]> {
        self.geo.map(|g| g.pixel_to_map(col, row))
    }

    /// Pixel coordinates of map coordinates, or `None` when the raster is
    /// not georeferenced (or its transform is singular).
    pub fn map_to_pixel(&self, x: f64, y: f64) -> Option<[f64; 2]> {
        self.geo?.map_to_pixel(x, y)
    }

    /// Map-frame bounds `(min, max)` of the raster, when georeferenced.
    pub fn map_bounds(&self) -> Option<([f64; 2], [f64; 2])> {
        self.geo.map(|g| g.bounds(self.width, self.height))
    }

    /// The samples of one band, or `None` when `band` is out of range.
    pub fn band(&self, band: usize) -> Option<Vec<T>> {
        if band >= self.bands {
            return None;
        }
        Some(
            self.data
                .iter()
                .skip(band)
                .step_by(self.bands)
                .copied()
                .collect(),
        )
    }

    /// The `width` x `height` block whose top-left pixel is `(col, row)`,
    /// with its georeference moved accordingly; `None` when the block does
    /// not lie inside the raster or is empty.
    pub fn window(&self, col: usize, row: usize, width: usize, height: usize) -> Option<Self> {
        if width == 0
            || height == 0
            || col.checked_add(width)? > self.width
            || row.checked_add(height)? > self.height
        {
            return None;
        }
        let row_len = width * self.bands;
        let mut data = Vec::with_capacity(row_len * height);
        for r in row..row + height {
            let start = (r * self.width + col) * self.bands;
            data.extend_from_slice(self.data.get(start..start + row_len)?);
        }
        let geo = self.geo.map(|g| {
            let [x0, y0] = g.pixel_to_map(col as f64, row as f64);
            let [_, a, b, _, c, d] = g.coeffs;
            GeoTransform {
                coeffs: [x0, a, b, y0, c, d],
            }
        });
        Some(Self {
            width,
            height,
            bands: self.bands,
            data,
            geo,
            crs: self.crs.clone(),
            nodata: self.nodata,
        })
    }
}

/// The transform used when a raster has none: map coordinates are pixel
/// coordinates.
const IDENTITY_TRANSFORM: GeoTransform = GeoTransform {
    coeffs: [0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
};

impl Raster<f32> {
    /// True when `v` is a real sample: finite and not the nodata value.
    pub fn is_valid(&self, v: f32) -> bool {
        v.is_finite() && self.nodata.is_none_or(|nd| v != nd as f32)
    }

    /// The smallest and largest valid sample of `band`, or `None` when it
    /// has none (one pass over the data).
    pub fn valid_range(&self, band: usize) -> Option<(f64, f64)> {
        if band >= self.bands {
            return None;
        }
        let mut range: Option<(f32, f32)> = None;
        for &v in self.data.iter().skip(band).step_by(self.bands) {
            if self.is_valid(v) {
                range = Some(match range {
                    None => (v, v),
                    Some((lo, hi)) => (lo.min(v), hi.max(v)),
                });
            }
        }
        range.map(|(lo, hi)| (f64::from(lo), f64::from(hi)))
    }

    /// Bilinear interpolation of `band` between pixel centres at pixel
    /// coordinates `(col, row)` (corner convention: the raster covers
    /// `[0, width] x [0, height]`).
    ///
    /// `None` outside the raster or when the pixel containing the point is
    /// invalid (nodata / NaN). Invalid neighbours are left out and the
    /// weights of the valid ones renormalised; within half a pixel of the
    /// border the edge pixels are extended.
    pub fn sample_bilinear(&self, col: f64, row: f64, band: usize) -> Option<f64> {
        let (w, h) = (self.width as f64, self.height as f64);
        if band >= self.bands || !(col >= 0.0 && col <= w && row >= 0.0 && row <= h) {
            return None;
        }
        let (last_c, last_r) = (self.width.checked_sub(1)?, self.height.checked_sub(1)?);
        let nearest_c = (col.floor() as usize).min(last_c);
        let nearest_r = (row.floor() as usize).min(last_r);
        if !self.is_valid(self.get(nearest_c, nearest_r, band)?) {
            return None;
        }
        let u = (col - 0.5).clamp(0.0, last_c as f64);
        let v = (row - 0.5).clamp(0.0, last_r as f64);
        let (c0, r0) = (u.floor() as usize, v.floor() as usize);
        let (c1, r1) = ((c0 + 1).min(last_c), (r0 + 1).min(last_r));
        let (fu, fv) = (u - c0 as f64, v - r0 as f64);
        let mut sum = 0.0;
        let mut weight = 0.0;
        for (c, r, wgt) in [
            (c0, r0, (1.0 - fu) * (1.0 - fv)),
            (c1, r0, fu * (1.0 - fv)),
            (c0, r1, (1.0 - fu) * fv),
            (c1, r1, fu * fv),
        ] {
            if wgt > 0.0
                && let Some(s) = self.get(c, r, band)
                && self.is_valid(s)
            {
                sum += wgt * f64::from(s);
                weight += wgt;
            }
        }
        (weight > 0.0).then(|| sum / weight)
    }
}

/// Band 0 as a height field. Without a georeference, map coordinates are
/// pixel coordinates. `height_range` scans every sample on each call; wrap
/// the raster in `skyloc_io::raster::Dsm` to compute it once.
impl ElevationModel for Raster<f32> {
    fn height_at(&self, x: f64, y: f64) -> Option<f64> {
        let [col, row] = self.geo.unwrap_or(IDENTITY_TRANSFORM).map_to_pixel(x, y)?;
        self.sample_bilinear(col, row, 0)
    }

    /// The range of the valid samples of band 0 ((0, 0) when there are none).
    fn height_range(&self) -> (f64, f64) {
        self.valid_range(0).unwrap_or((0.0, 0.0))
    }

    /// The smaller pixel side.
    fn resolution(&self) -> f64 {
        let [sx, sy] = self.geo.unwrap_or(IDENTITY_TRANSFORM).pixel_size();
        sx.min(sy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> Raster<f32> {
        // 3 x 2, heights 0..5, pixel 2 m, origin (100, 50), north up.
        let mut r = Raster::new(3, 2, 1, vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]).unwrap();
        r.geo = Some(GeoTransform::north_up(100.0, 50.0, 2.0, 2.0));
        r
    }

    #[test]
    fn bilinear_between_centres() {
        let r = grid();
        // Pixel centres give the samples.
        assert_eq!(r.height_at(101.0, 49.0), Some(0.0));
        assert_eq!(r.height_at(105.0, 47.0), Some(5.0));
        // Midway between the four top-left centres.
        assert_eq!(r.height_at(102.0, 48.0), Some(2.0));
        // Edge extension within half a pixel, None outside.
        assert_eq!(r.height_at(100.0, 50.0), Some(0.0));
        assert_eq!(r.height_at(106.0, 46.0), Some(5.0));
        assert_eq!(r.height_at(99.9, 49.0), None);
        assert_eq!(r.height_at(101.0, 50.1), None);
        assert_eq!(r.height_at(f64::NAN, 49.0), None);
        assert_eq!(r.height_range(), (0.0, 5.0));
        assert_eq!(r.resolution(), 2.0);
    }

    #[test]
    fn nodata_and_nan_are_holes() {
        let mut r = grid();
        r.nodata = Some(-9999.0);
        r.data[1] = -9999.0;
        r.data[5] = f32::NAN;
        assert_eq!(r.height_at(103.0, 49.0), None);
        assert_eq!(r.height_at(105.0, 47.0), None);
        // Neighbours of a hole: renormalised over valid samples.
        assert_eq!(
            r.height_at(101.5, 48.0),
            Some((0.75 * 0.5 * 0.0 + 0.75 * 0.5 * 3.0 + 0.25 * 0.5 * 4.0) / 0.875)
        );
        assert_eq!(r.height_range(), (0.0, 4.0));
        let all_nodata = Raster::new(1, 1, 1, vec![f32::NAN]).unwrap();
        assert_eq!(all_nodata.height_range(), (0.0, 0.0));
        assert_eq!(all_nodata.height_at(0.5, 0.5), None);
    }

    #[test]
    fn windows_and_bands() {
        let mut r = Raster::new(3, 2, 2, (0..12).collect::<Vec<u16>>()).unwrap();
        r.geo = Some(GeoTransform::north_up(10.0, 20.0, 1.0, 1.0));
        assert!(Raster::new(3, 2, 2, vec![0u8; 11]).is_err());
        assert_eq!(r.band(1).unwrap(), vec![1, 3, 5, 7, 9, 11]);
        assert_eq!(r.band(2), None);
        let w = r.window(1, 1, 2, 1).unwrap();
        assert_eq!(w.data, vec![8, 9, 10, 11]);
        assert_eq!(w.geo.unwrap().coeffs, [11.0, 1.0, 0.0, 19.0, 0.0, -1.0]);
        assert!(r.window(2, 0, 2, 1).is_none());
        assert!(r.window(0, 0, 0, 1).is_none());
        assert_eq!(r.map_to_pixel(11.5, 19.5), Some([1.5, 0.5]));
        assert_eq!(r.pixel_to_map(3.0, 2.0), Some([13.0, 18.0]));
        assert_eq!(r.map_bounds(), Some(([10.0, 18.0], [13.0, 20.0])));
    }
}

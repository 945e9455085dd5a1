//! Top-down depth maps from a (cropped) cloud (spec-dataset section 8).
//!
//! Three splats of a sparse top-down projection followed by a `K x K`
//! weighted neighbourhood average:
//!
//! - [`splat`] (ours, the default): a north-up metric grid (georeferenced
//!   in the cloud's frame), one point per cell chosen deterministically
//!   (the **highest** point, i.e. nearest to a camera above; ties keep the
//!   first in input order), per-cell inverse-distance weights
//!   `s = 1/(dx^2+dy^2+eps)` with `(dx, dy)` the point's offset from its
//!   **cell centre** in pixel units, and either a box average (cost
//!   `O(W*H)` whatever `K`, separable prefix sums in `f64`) or a true
//!   inverse-distance kernel. Values are metres (height or depth), with a
//!   validity mask instead of a `+1e-6` bias, and 16-bit output with the
//!   metric scale recorded ([`write_depth_png`]).
//! - [`gta_splat`]: the GTA-UAV-MM reference, 960 x 540, 11 x 11 box,
//!   min-max to `u16` (bit-identical to the numpy reference).
//! - [`visloc_splat`]: the UAV-VisLoc-MM reference, yaw-aligned, 13 x 13
//!   inverse-distance kernel, `u8`.
//!
//! What ours fixes: the reference measures the in-cell offset from the
//! cell corner (so weights favour corners) and keeps the last point of a
//! cell (order-dependent: a ground point may hide a roof); it normalises
//! heights per frame (no metric meaning, no scale stored); its `+1e-6`
//! turns "no support" into 0, indistinguishable from the lowest height.

use crate::{Error, Result};
use rayon::prelude::*;
use skyloc_core::raster::{GeoTransform, Raster};

mod boxsum;
mod png;
mod reference;

pub use png::{
    DEPTH_PNG_NODATA, DepthPngMeta, depth_sidecar_path, encode_depth_u16, read_depth_meta,
    read_depth_png, write_depth_png, write_png_u8, write_png_u16,
};
pub use reference::{
    GTA_HALF_KERNEL, GTA_HEIGHT, GTA_WIDTH, GtaSplatParams, MAX_GRID_SIDE, MODEL_INPUT_SIZE,
    REFERENCE_EPS, VISLOC_CENTRE_WEIGHT, VISLOC_HALF_KERNEL, VislocSplatParams, gta_splat,
    resize_bilinear_u16, visloc_splat,
};

/// Default softening of ours, in pixel units squared: a point at its cell
/// centre weighs `1/0.1 = 10`, one at a cell corner `1/0.6`.
pub const DEFAULT_WEIGHT_EPS: f64 = 0.1;
/// Default half-width of ours (11 x 11, as GTA-UAV).
pub const DEFAULT_HALF_KERNEL: usize = 5;
/// PNG units spanned by a depth map's valid range (1..=65535).
const DEPTH_PNG_SPAN: f64 = 65534.0;
/// Scale used when every valid value is equal (metres per unit).
const FLAT_SCALE_M: f64 = 1e-3;

/// The neighbourhood average of [`splat`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum SplatKernel {
    /// `value = box(s*v) / box(s)` over `(2 half + 1)^2` cells; `O(W*H)`
    /// independent of `half`.
    Box {
        /// Half-width.
        half: usize,
    },
    /// `value = sum s*w*v / sum s*w` with `w = 1/(d^2 + eps)`, `d` the
    /// distance in pixels from the output pixel centre to the point's
    /// sub-pixel position, over `(2 half + 1)^2` cells; `O(W*H*K^2)`.
    InverseDistance {
        /// Half-width.
        half: usize,
    },
}

impl SplatKernel {
    fn half(self) -> usize {
        match self {
            Self::Box { half } | Self::InverseDistance { half } => half,
        }
    }
}

/// The grid of [`splat`] in the cloud's frame.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum SplatExtent {
    /// The xy bounds of the finite points (the reference's choice).
    FitCloud,
    /// Explicit bounds `min`, `max` (x, y); points outside are dropped.
    Bounds {
        /// Lower-left corner.
        min: [f64; 2],
        /// Upper-right corner.
        max: [f64; 2],
    },
    /// A grid of `gsd_m` square pixels centred on `centre` (e.g. `[0, 0]`,
    /// the camera, for [`crate::cloud::CropFrame::WorldOffset`] clouds).
    Gsd {
        /// Grid centre (x, y).
        centre: [f64; 2],
        /// Pixel size in metres.
        gsd_m: f64,
    },
}

/// What the depth map holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum SplatValue {
    /// `z` (metres; for camera-offset clouds, relative to the camera).
    #[default]
    Height,
    /// `-z`: distance below the origin (the camera, for
    /// [`crate::cloud::CropFrame::WorldOffset`] clouds).
    Depth,
}

impl SplatValue {
    /// `"height"` or `"depth"`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Height => "height",
            Self::Depth => "depth",
        }
    }
}

/// Parameters of [`splat`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SplatParams {
    /// Grid columns.
    pub width: usize,
    /// Grid rows.
    pub height: usize,
    /// Grid placement.
    pub extent: SplatExtent,
    /// Neighbourhood average.
    pub kernel: SplatKernel,
    /// Softening `eps` of the weights (pixel units squared, > 0).
    pub weight_eps: f64,
    /// Stored quantity.
    pub value: SplatValue,
}

impl Default for SplatParams {
    fn default() -> Self {
        Self {
            width: MODEL_INPUT_SIZE,
            height: MODEL_INPUT_SIZE,
            extent: SplatExtent::FitCloud,
            kernel: SplatKernel::Box {
                half: DEFAULT_HALF_KERNEL,
            },
            weight_eps: DEFAULT_WEIGHT_EPS,
            value: SplatValue::Height,
        }
    }
}

/// A metric top-down depth map.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthMap {
    /// Values in metres (0 where invalid), north-up: row 0 is the largest
    /// `y`; `geo` maps pixels to the cloud's frame.
    pub values: Raster<f32>,
    /// Per pixel: at least one occupied cell in its window.
    pub valid: Vec<bool>,
    /// Metres per 16-bit PNG unit (see [`write_depth_png`]).
    pub scale_m_per_unit: f64,
    /// Metres at PNG unit 0: `value = offset_m + scale_m_per_unit * u`.
    pub offset_m: f64,
    /// What the values are.
    pub quantity: SplatValue,
}

/// The grid bounds `(x0, y_top, pixel_w, pixel_h)` of a splat.
fn grid_bounds(pts: &[[f64; 3]], params: &SplatParams) -> Result<(f64, f64, f64, f64)> {
    let (w, h) = (params.width as f64, params.height as f64);
    let (min, max) = match params.extent {
        SplatExtent::FitCloud => {
            let mut lo = [f64::INFINITY; 2];
            let mut hi = [f64::NEG_INFINITY; 2];
            for p in pts.iter().filter(|p| p.iter().all(|v| v.is_finite())) {
                for k in 0..2 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
            // A degenerate extent becomes one unit wide around the points.
            for k in 0..2 {
                if hi[k] <= lo[k] {
                    lo[k] -= 0.5;
                    hi[k] += 0.5;
                }
            }
            (lo, hi)
        }
        SplatExtent::Bounds { min, max } => (min, max),
        SplatExtent::Gsd { centre, gsd_m } => {
            if !(gsd_m.is_finite() && gsd_m > 0.0) {
                return Err(Error::params(format!(
                    "splat: gsd {gsd_m} must be positive"
                )));
            }
            let (hx, hy) = (0.5 * w * gsd_m, 0.5 * h * gsd_m);
            (
                [centre[0] - hx, centre[1] - hy],
                [centre[0] + hx, centre[1] + hy],
            )
        }
    };
    let ok = min.iter().chain(&max).all(|v| v.is_finite()) && max[0] > min[0] && max[1] > min[1];
    if !ok {
        return Err(Error::params(format!(
            "splat: invalid grid bounds {min:?} .. {max:?}"
        )));
    }
    Ok((min[0], max[1], (max[0] - min[0]) / w, (max[1] - min[1]) / h))
}

/// One chosen point per cell: value, offsets from the cell centre (px).
#[derive(Clone, Copy)]
struct Cell {
    v: f64,
    fx: f64,
    fy: f64,
}

/// The highest point of a cell so far (`z = -inf`: none).
#[derive(Clone, Copy)]
struct Rec {
    z: f64,
    fx: f64,
    fy: f64,
}

impl Rec {
    const EMPTY: Self = Self {
        z: f64::NEG_INFINITY,
        fx: 0.0,
        fy: 0.0,
    };
}

/// In-grid points grouped by grid row, input order kept within a row.
struct RowBins {
    /// `starts[r]..starts[r + 1]` indexes row `r`'s points in `pts`.
    starts: Vec<usize>,
    /// `(u, t, z)`: column and row coordinates in pixels, and height.
    pts: Vec<[f64; 3]>,
    width: usize,
}

impl RowBins {
    fn new(
        points: &[[f64; 3]],
        (x0, y_top, pw, ph): (f64, f64, f64, f64),
        w: usize,
        h: usize,
    ) -> Self {
        let (wf, hf) = (w as f64, h as f64);
        let locate = |p: &[f64; 3]| -> Option<(usize, [f64; 3])> {
            if !p.iter().all(|v| v.is_finite()) {
                return None;
            }
            let u = (p[0] - x0) / pw;
            let t = (y_top - p[1]) / ph;
            if !((0.0..=wf).contains(&u) && (0.0..=hf).contains(&t)) {
                return None;
            }
            Some(((t as usize).min(h - 1), [u, t, p[2]]))
        };
        // Two passes over the points (count, then place), each locating
        // the point again: cheaper than keeping N located records.
        let mut starts = vec![0usize; h + 1];
        for p in points {
            if let Some((r, _)) = locate(p) {
                starts[r + 1] += 1;
            }
        }
        for r in 0..h {
            starts[r + 1] += starts[r];
        }
        let mut fill = starts.clone();
        let mut pts = vec![[0.0; 3]; starts[h]];
        for p in points {
            if let Some((r, q)) = locate(p) {
                pts[fill[r]] = q;
                fill[r] += 1;
            }
        }
        Self {
            starts,
            pts,
            width: w,
        }
    }

    /// The highest point of every cell of row `r` (first on ties), with
    /// its offsets from the cell centre, into `best` (`width` long).
    fn winners(&self, r: usize, best: &mut [Rec]) {
        best.fill(Rec::EMPTY);
        let (a, b) = (self.starts[r], self.starts[r + 1]);
        for &[u, t, z] in &self.pts[a..b] {
            let c = (u as usize).min(self.width - 1);
            let rec = &mut best[c];
            if z > rec.z {
                *rec = Rec {
                    z,
                    fx: u - c as f64 - 0.5,
                    fy: t - r as f64 - 0.5,
                };
            }
        }
    }
}

/// Our top-down splat (see the module docs). Errors on an empty cloud,
/// a zero or oversized grid, or bad bounds; points outside the grid and
/// non-finite points are ignored. Deterministic and independent of the
/// thread count.
///
/// Cost: the points are binned by grid row (a counting sort), each row's
/// cells keep their highest point and its offsets, then `O(W*H)` for
/// [`SplatKernel::Box`] whatever its size (two-channel separable prefix
/// sums streamed row by row, no `W x H` intermediate), `O(W*H*K^2)` for
/// [`SplatKernel::InverseDistance`]. A pixel is valid when its window
/// holds an occupied cell, tested exactly as "weight sum > 0".
pub fn splat(points: &[[f64; 3]], params: &SplatParams) -> Result<DepthMap> {
    let (w, h) = (params.width, params.height);
    let half = params.kernel.half();
    reference::check_grid(w, h, half)?;
    let eps = params.weight_eps;
    if !(eps.is_finite() && eps > 0.0) {
        return Err(Error::params(format!(
            "splat: weight_eps {eps} must be positive"
        )));
    }
    let finite = |p: &[f64; 3]| p.iter().all(|v| v.is_finite());
    if !points.iter().any(finite) {
        return Err(Error::params("splat: no finite point"));
    }
    let (x0, y_top, pw, ph) = grid_bounds(points, params)?;
    let sign = match params.value {
        SplatValue::Height => 1.0,
        SplatValue::Depth => -1.0,
    };
    // The in-grid points binned by grid row (a stable counting sort, so a
    // row keeps input order), as (u, t, z) in pixel units: every later
    // pass works on one row at a time, in cache, and no W x H record grid
    // is needed.
    let bins = RowBins::new(points, (x0, y_top, pw, ph), w, h);
    let mut best = vec![Rec::EMPTY; w];
    // Values relative to the smallest occupied value keep the sums small.
    // The winners of each row are found twice (here and when the box sum
    // asks for the row): a second pass over the binned points is cheaper
    // than keeping a W x H grid of them, and gives the same records.
    let mut base = f64::INFINITY;
    for r in 0..h {
        bins.winners(r, &mut best);
        for rec in best.iter().filter(|b| b.z > f64::NEG_INFINITY) {
            base = base.min(sign * rec.z);
        }
    }
    if !base.is_finite() {
        return Err(Error::params("splat: no point falls inside the grid"));
    }
    let cell_of = |rec: &Rec| -> Option<Cell> {
        (rec.z > f64::NEG_INFINITY).then_some(Cell {
            v: sign * rec.z,
            fx: rec.fx,
            fy: rec.fy,
        })
    };
    let mut data = vec![0f32; w * h];
    let mut valid = vec![false; w * h];
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut put = |k: usize, [n, d]: [f64; 2]| {
        if d > 0.0 {
            let v = (base + n / d) as f32;
            data[k] = v;
            valid[k] = true;
            lo = lo.min(f64::from(v));
            hi = hi.max(f64::from(v));
        }
    };
    match params.kernel {
        SplatKernel::Box { half } => {
            // Streamed: the weighted pairs of a row are made as the box
            // sum asks for them, and its output rows are finished at once
            // (the same bits as the whole-grid prefix sums).
            boxsum::box_sum2_streamed(
                w,
                h,
                half,
                |r, row| {
                    bins.winners(r, &mut best);
                    for (o, rec) in row.iter_mut().zip(&best) {
                        *o = match cell_of(rec) {
                            Some(c) => {
                                let s = 1.0 / (c.fx * c.fx + c.fy * c.fy + eps);
                                [s * (c.v - base), s]
                            }
                            None => [0.0; 2],
                        };
                    }
                },
                |r, sums| {
                    for (c, &v) in sums.iter().enumerate() {
                        put(r * w + c, v);
                    }
                },
            );
        }
        SplatKernel::InverseDistance { half } => {
            let mut cells: Vec<Option<Cell>> = Vec::with_capacity(w * h);
            for r in 0..h {
                bins.winners(r, &mut best);
                cells.extend(best.iter().map(cell_of));
            }
            for (k, v) in idw(&cells, w, h, half, eps, base).into_iter().enumerate() {
                put(k, v);
            }
        }
    }
    let scale = if hi > lo {
        (hi - lo) / DEPTH_PNG_SPAN
    } else {
        FLAT_SCALE_M
    };
    let mut values = Raster::new(w, h, 1, data)?;
    values.geo = Some(GeoTransform::north_up(x0, y_top, pw, ph));
    Ok(DepthMap {
        values,
        valid,
        scale_m_per_unit: scale,
        offset_m: lo - scale,
        quantity: params.value,
    })
}

/// Inverse-distance kernel, gathered per output row (parallel, ordered):
/// `[sum s*w*(v - base), sum s*w]` per pixel.
fn idw(
    cells: &[Option<Cell>],
    w: usize,
    h: usize,
    half: usize,
    eps: f64,
    base: f64,
) -> Vec<[f64; 2]> {
    let rows: Vec<Vec<[f64; 2]>> = (0..h)
        .into_par_iter()
        .map(|r| {
            (0..w)
                .map(|c| {
                    let (mut n, mut d) = (0.0, 0.0);
                    for rr in r.saturating_sub(half)..(r + half + 1).min(h) {
                        for cc in c.saturating_sub(half)..(c + half + 1).min(w) {
                            if let Some(cell) = cells[rr * w + cc] {
                                let s = 1.0 / (cell.fx * cell.fx + cell.fy * cell.fy + eps);
                                let dx = cc as f64 + cell.fx - c as f64;
                                let dy = rr as f64 + cell.fy - r as f64;
                                let wgt = s / (dx * dx + dy * dy + eps);
                                n += wgt * (cell.v - base);
                                d += wgt;
                            }
                        }
                    }
                    [n, d]
                })
                .collect()
        })
        .collect();
    rows.concat()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(n: usize, seed: u64) -> Vec<[f64; 3]> {
        let mut s = seed;
        let mut u = move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n)
            .map(|_| [u() * 100.0, u() * 60.0, 30.0 + u() * 20.0])
            .collect()
    }

    /// Independent naive box version of ours: for each output pixel, loop
    /// over all occupied cells.
    fn naive_ours(pts: &[[f64; 3]], w: usize, h: usize, half: i64, eps: f64) -> Vec<Option<f64>> {
        let (x0, x1) = (0.0, 100.0);
        let (y0, y1) = (0.0, 60.0);
        let (pw, ph) = ((x1 - x0) / w as f64, (y1 - y0) / h as f64);
        let mut best: std::collections::BTreeMap<(i64, i64), (f64, f64)> = Default::default();
        for p in pts {
            let u = (p[0] - x0) / pw;
            let t = (y1 - p[1]) / ph;
            let c = (u.floor() as i64).min(w as i64 - 1);
            let r = (t.floor() as i64).min(h as i64 - 1);
            let (fx, fy) = (u - c as f64 - 0.5, t - r as f64 - 0.5);
            let s = 1.0 / (fx * fx + fy * fy + eps);
            let e = best.entry((r, c)).or_insert((f64::NEG_INFINITY, 0.0));
            if p[2] > e.0 {
                *e = (p[2], s);
            }
        }
        let mut out = Vec::new();
        for r in 0..h as i64 {
            for c in 0..w as i64 {
                let (mut n, mut d) = (0.0, 0.0);
                for (&(rr, cc), &(z, s)) in &best {
                    if (rr - r).abs() <= half && (cc - c).abs() <= half {
                        n += s * z;
                        d += s;
                    }
                }
                out.push((d > 0.0).then(|| n / d));
            }
        }
        out
    }

    fn params(w: usize, h: usize, kernel: SplatKernel) -> SplatParams {
        SplatParams {
            width: w,
            height: h,
            extent: SplatExtent::Bounds {
                min: [0.0, 0.0],
                max: [100.0, 60.0],
            },
            kernel,
            ..SplatParams::default()
        }
    }

    #[test]
    fn box_splat_matches_naive() {
        let pts = cloud(150, 4);
        for half in [0, 1, 3] {
            let m = splat(&pts, &params(25, 15, SplatKernel::Box { half })).unwrap();
            let naive = naive_ours(&pts, 25, 15, half as i64, DEFAULT_WEIGHT_EPS);
            for ((v, ok), e) in m.values.data.iter().zip(&m.valid).zip(&naive) {
                match e {
                    Some(e) => {
                        assert!(*ok);
                        assert!((f64::from(*v) - e).abs() < 1e-4, "{v} vs {e}");
                    }
                    None => assert!(!*ok),
                }
            }
        }
    }

    #[test]
    fn k_independent_large_kernel_equals_naive() {
        // Large kernels through the O(WH) path still equal the naive sum.
        let pts = cloud(60, 8);
        let m = splat(&pts, &params(30, 20, SplatKernel::Box { half: 20 })).unwrap();
        let naive = naive_ours(&pts, 30, 20, 20, DEFAULT_WEIGHT_EPS);
        for (v, e) in m.values.data.iter().zip(&naive) {
            assert!((f64::from(*v) - e.unwrap()).abs() < 1e-4);
        }
    }

    #[test]
    fn plane_gives_constant_map() {
        let pts: Vec<[f64; 3]> = cloud(2000, 2)
            .into_iter()
            .map(|p| [p[0], p[1], 12.5])
            .collect();
        for kernel in [
            SplatKernel::Box { half: 2 },
            SplatKernel::InverseDistance { half: 2 },
        ] {
            let m = splat(&pts, &params(40, 24, kernel)).unwrap();
            assert!(m.valid.iter().all(|&v| v));
            assert!(m.values.data.iter().all(|&v| (v - 12.5).abs() < 1e-5));
        }
    }

    #[test]
    fn highest_point_wins_and_north_up() {
        let pts = vec![
            [0.5, 59.5, 1.0],
            [0.5, 59.5, 9.0],
            [0.5, 59.5, 3.0],
            [99.5, 0.5, -2.0],
        ];
        let m = splat(&pts, &params(10, 6, SplatKernel::Box { half: 0 })).unwrap();
        assert_eq!(m.values.data[0], 9.0); // top-left = north-west
        assert_eq!(m.values.data[59], -2.0); // bottom-right = south-east
        assert!(!m.valid[1]);
        let d = splat(
            &pts,
            &SplatParams {
                value: SplatValue::Depth,
                ..params(10, 6, SplatKernel::Box { half: 0 })
            },
        )
        .unwrap();
        assert_eq!(d.values.data[0], -9.0);
        let g = m.values.geo.unwrap();
        assert_eq!(g.pixel_to_map(0.0, 0.0), [0.0, 60.0]);
    }

    #[test]
    fn idw_matches_direct() {
        let pts = cloud(80, 5);
        let m = splat(
            &pts,
            &params(12, 8, SplatKernel::InverseDistance { half: 2 }),
        )
        .unwrap();
        // Direct: sub-pixel positions of the highest point per cell.
        let (pw, ph) = (100.0 / 12.0, 60.0 / 8.0);
        let mut best: std::collections::BTreeMap<(i64, i64), [f64; 3]> = Default::default();
        for p in &pts {
            let (u, t) = (p[0] / pw, (60.0 - p[1]) / ph);
            let key = ((t.floor() as i64).min(7), (u.floor() as i64).min(11));
            let e = best.entry(key).or_insert([u, t, f64::NEG_INFINITY]);
            if p[2] > e[2] {
                *e = [u, t, p[2]];
            }
        }
        for r in 0..8i64 {
            for c in 0..12i64 {
                let (mut n, mut d) = (0.0, 0.0);
                for (&(rr, cc), &[u, t, z]) in &best {
                    if (rr - r).abs() <= 2 && (cc - c).abs() <= 2 {
                        let (fx, fy) = (u - cc as f64 - 0.5, t - rr as f64 - 0.5);
                        let s = 1.0 / (fx * fx + fy * fy + 0.1);
                        let (dx, dy) = (u - 0.5 - c as f64, t - 0.5 - r as f64);
                        let wgt = s / (dx * dx + dy * dy + 0.1);
                        n += wgt * z;
                        d += wgt;
                    }
                }
                let i = (r * 12 + c) as usize;
                assert_eq!(m.valid[i], d > 0.0);
                if d > 0.0 {
                    assert!((f64::from(m.values.data[i]) - n / d).abs() < 1e-4);
                }
            }
        }
    }

    #[test]
    fn deterministic_across_threads() {
        let pts = cloud(5000, 6);
        let p = params(200, 120, SplatKernel::Box { half: 5 });
        let a = splat(&pts, &p).unwrap();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let b = pool.install(|| splat(&pts, &p).unwrap());
        assert_eq!(a, b);
        let g = GtaSplatParams {
            width: 96,
            height: 54,
            ..GtaSplatParams::default()
        };
        assert_eq!(
            gta_splat(&pts, &g).unwrap(),
            pool.install(|| gta_splat(&pts, &g).unwrap())
        );
    }

    #[test]
    fn png_round_trip_within_one_step() {
        let pts = cloud(3000, 12);
        let m = splat(&pts, &params(64, 40, SplatKernel::Box { half: 2 })).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("frame_0001.png");
        let meta = write_depth_png(&path, &m).unwrap();
        assert_eq!(read_depth_meta(&path).unwrap(), meta);
        let back = read_depth_png(&path, &meta).unwrap();
        assert_eq!(back.valid, m.valid);
        assert_eq!(back.values.geo, m.values.geo);
        for (a, b) in back.values.data.iter().zip(&m.values.data) {
            assert!(
                (f64::from(*a) - f64::from(*b)).abs() <= meta.scale_m_per_unit * 0.5 + 1e-5,
                "{a} vs {b}"
            );
        }
        // Reference PNG writers.
        let g = gta_splat(
            &pts,
            &GtaSplatParams {
                width: 32,
                height: 18,
                ..GtaSplatParams::default()
            },
        )
        .unwrap();
        write_png_u16(&dir.path().join("gta.png"), &g).unwrap();
        let v = visloc_splat(&pts, 30.0, &VislocSplatParams::default()).unwrap();
        write_png_u8(&dir.path().join("visloc.png"), &v).unwrap();
        // A non-16-bit PNG is rejected with an error.
        assert!(read_depth_png(&dir.path().join("visloc.png"), &meta).is_err());
    }

    #[test]
    fn bad_params_are_errors() {
        let pts = cloud(10, 1);
        assert!(splat(&[], &SplatParams::default()).is_err());
        let p = SplatParams {
            weight_eps: 0.0,
            ..SplatParams::default()
        };
        assert!(splat(&pts, &p).is_err());
        let p = SplatParams {
            extent: SplatExtent::Bounds {
                min: [1e6, 1e6],
                max: [1e6 + 1.0, 1e6 + 1.0],
            },
            ..SplatParams::default()
        };
        assert!(splat(&pts, &p).is_err());
    }
}

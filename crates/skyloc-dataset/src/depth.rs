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
/// Output rows per parallel band of the box splat (fixed, so that results
/// never depend on the thread count; each band also streams the kernel's
/// half-width of rows on either side).
const BAND_ROWS: usize = 96;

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
    /// Softening `eps` of the weights (pixel units squared, > 0, within
    /// f32's normal range: the box splat computes its weights in f32).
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

/// The highest point of every cell of one grid row, as three columns
/// (`z = -inf`: an empty cell); heights relative to [`RowBins::zref`],
/// offsets from the cell centre in pixels. Columns of `f32` (what the
/// binned points hold) let the per-cell weight loop vectorise.
struct RowBest {
    z: Vec<f32>,
    fx: Vec<f32>,
    fy: Vec<f32>,
}

impl RowBest {
    fn new(w: usize) -> Self {
        Self {
            z: vec![f32::NEG_INFINITY; w],
            fx: vec![0.0; w],
            fy: vec![0.0; w],
        }
    }
}

/// How far (pixels) outside the grid a point may round and still count as
/// on its edge (see `RowBins::new`).
const EDGE_SLACK_PX: f64 = 1e-9;

/// Points per binning task (fixed, so results never depend on threads).
const BIN_CHUNK: usize = 1 << 16;

/// In-grid points grouped by grid row, input order kept within a row: the
/// points are cut into fixed chunks of [`BIN_CHUNK`], each chunk is binned
/// by a counting sort (in parallel), and row `r` is the concatenation of
/// the chunks' row `r`, in chunk order.
struct RowBins {
    chunks: Vec<ChunkBins>,
    /// Heights are stored relative to this (the first in-grid point's).
    zref: f64,
}

/// A binned point: its column, its offsets from the cell centre (pixels,
/// within +-0.5) and its height relative to [`RowBins::zref`], in 16
/// bytes (`f32` offsets keep 1e-7 px, the relative height the relief's
/// 7 digits; half the memory traffic of `f64` coordinates).
#[derive(Clone, Copy)]
struct Binned {
    col: u32,
    fx: f32,
    fy: f32,
    dz: f32,
}

/// The points of one chunk, binned by row.
struct ChunkBins {
    /// `starts[r]..starts[r + 1]` indexes row `r`'s points in `pts`.
    starts: Vec<usize>,
    pts: Vec<Binned>,
}

impl RowBins {
    fn new(
        points: &[[f64; 3]],
        (x0, y_top, pw, ph): (f64, f64, f64, f64),
        w: usize,
        h: usize,
    ) -> Self {
        let (wf, hf) = (w as f64, h as f64);
        // Grid coordinates (u, t) of a finite point inside the grid, by
        // multiplications with the reciprocal pixel sizes. The cell rule:
        // u = (x - x0) * (1 / pw), t = (y_top - y) * (1 / ph); a point with
        // u in [-EDGE_SLACK_PX, W + EDGE_SLACK_PX] (t likewise) is in the
        // grid, clamped into [0, W] x [0, H], in cell (floor(u), floor(t)),
        // the far edge in the last cell. The slack keeps the points that
        // define a fitted extent, which rounding can put a few ulps outside.
        let (ipw, iph) = (1.0 / pw, 1.0 / ph);
        let in_grid = |p: &[f64; 3]| -> Option<(f64, f64)> {
            if !p.iter().all(|v| v.is_finite()) {
                return None;
            }
            let u = (p[0] - x0) * ipw;
            let t = (y_top - p[1]) * iph;
            let inside = (-EDGE_SLACK_PX..=wf + EDGE_SLACK_PX).contains(&u)
                && (-EDGE_SLACK_PX..=hf + EDGE_SLACK_PX).contains(&t);
            inside.then_some((u.clamp(0.0, wf), t.clamp(0.0, hf)))
        };
        let zref = points
            .iter()
            .find(|p| in_grid(p).is_some())
            .map_or(0.0, |p| p[2]);
        let locate = |p: &[f64; 3]| -> Option<(usize, Binned)> {
            let (u, t) = in_grid(p)?;
            // u, t >= 0 here; u32 conversions are cheaper than usize ones.
            let (c, r) = (
                (u as u32 as usize).min(w - 1),
                (t as u32 as usize).min(h - 1),
            );
            Some((
                r,
                Binned {
                    col: c as u32,
                    fx: (u - c as f64 - 0.5) as f32,
                    fy: (t - r as f64 - 0.5) as f32,
                    dz: (p[2] - zref) as f32,
                },
            ))
        };
        let row_of = |p: &[f64; 3]| -> Option<usize> {
            let (_, t) = in_grid(p)?;
            Some((t as u32 as usize).min(h - 1))
        };
        // Two passes over a chunk (count rows, then place located points):
        // cheaper than keeping N located records.
        let chunks = points
            .par_chunks(BIN_CHUNK)
            .map(|chunk| {
                let mut starts = vec![0usize; h + 1];
                for p in chunk {
                    if let Some(r) = row_of(p) {
                        starts[r + 1] += 1;
                    }
                }
                for r in 0..h {
                    starts[r + 1] += starts[r];
                }
                let mut fill = starts.clone();
                let empty = Binned {
                    col: 0,
                    fx: 0.0,
                    fy: 0.0,
                    dz: 0.0,
                };
                let mut pts = vec![empty; starts[h]];
                for p in chunk {
                    if let Some((r, q)) = locate(p) {
                        pts[fill[r]] = q;
                        fill[r] += 1;
                    }
                }
                ChunkBins { starts, pts }
            })
            .collect();
        Self { chunks, zref }
    }

    /// The smallest `sign * dz` of the binned points (`inf` when none).
    fn min_value(&self, sign: f64) -> f64 {
        self.chunks
            .iter()
            .flat_map(|c| &c.pts)
            .map(|p| sign * f64::from(p.dz))
            .fold(f64::INFINITY, f64::min)
    }

    /// The highest point of every cell of row `r` (first on ties), with
    /// its offsets from the cell centre, into `best`.
    fn winners(&self, r: usize, best: &mut RowBest) {
        best.z.fill(f32::NEG_INFINITY);
        for chunk in &self.chunks {
            let (a, b) = (chunk.starts[r], chunk.starts[r + 1]);
            for p in &chunk.pts[a..b] {
                let c = p.col as usize;
                if let (Some(z), Some(fx), Some(fy)) =
                    (best.z.get_mut(c), best.fx.get_mut(c), best.fy.get_mut(c))
                    && p.dz > *z
                {
                    (*z, *fx, *fy) = (p.dz, p.fx, p.fy);
                }
            }
        }
    }
}

/// Our top-down splat (see the module docs). Errors on an empty cloud,
/// a zero or oversized grid, or bad bounds; points outside the grid and
/// non-finite points are ignored. Deterministic and independent of the
/// thread count.
///
/// Cost: the points are binned by grid row (a counting sort per fixed
/// chunk of points, in parallel), each row's cells keep their highest
/// point and its offsets, then `O(W*H)` for [`SplatKernel::Box`] whatever
/// its size (two-channel separable prefix sums streamed row by row in
/// fixed bands of rows, in parallel, each band re-reading the kernel's
/// half-width of rows on either side; no `W x H` intermediate),
/// `O(W*H*K^2)` for [`SplatKernel::InverseDistance`]. A pixel is valid when its window
/// holds an occupied cell, tested exactly as "weight sum > 0".
pub fn splat(points: &[[f64; 3]], params: &SplatParams) -> Result<DepthMap> {
    let (w, h) = (params.width, params.height);
    let half = params.kernel.half();
    reference::check_grid(w, h, half)?;
    let eps = params.weight_eps;
    // The box splat computes its weights in f32.
    if !(eps.is_finite() && eps >= f64::from(f32::MIN_POSITIVE) && eps <= f64::from(f32::MAX)) {
        return Err(Error::params(format!(
            "splat: weight_eps {eps} must be positive, within f32's normal range"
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
    // Values relative to the smallest value of an in-grid point keep the
    // sums small (every cell's value is at least that, and the result does
    // not depend on it but for rounding). Cell records hold heights
    // relative to `bins.zref`, so `base` is relative to `sign * zref` too,
    // and `offset` turns relative output values back into absolute ones.
    let base = bins.min_value(sign);
    if !base.is_finite() {
        return Err(Error::params("splat: no point falls inside the grid"));
    }
    let offset = sign * bins.zref + base;
    let push_cells = |best: &RowBest, cells: &mut Vec<Option<Cell>>| {
        let row = best.z.iter().zip(&best.fx).zip(&best.fy);
        cells.extend(row.map(|((&z, &fx), &fy)| {
            (z > f32::NEG_INFINITY).then(|| Cell {
                v: sign * f64::from(z),
                fx: f64::from(fx),
                fy: f64::from(fy),
            })
        }));
    };
    let mut data = vec![0f32; w * h];
    let mut valid = vec![false; w * h];
    // Output pixels from their sums: value and validity, and the value
    // range of the valid ones.
    // Branch-free, so that it vectorises: an empty window (`d == 0`)
    // divides by 1 and is masked.
    let put_rows = |data: &mut [f32], valid: &mut [bool], sums: &[[f64; 2]]| -> (f32, f32) {
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        for ((o, ok), &[n, d]) in data.iter_mut().zip(valid.iter_mut()).zip(sums) {
            let has = d > 0.0;
            let v = (offset + n / if has { d } else { 1.0 }) as f32;
            *o = if has { v } else { 0.0 };
            *ok = has;
            lo = if has { lo.min(v) } else { lo };
            hi = if has { hi.max(v) } else { hi };
        }
        (lo, hi)
    };
    let (lo, hi) = match params.kernel {
        SplatKernel::Box { half } => {
            // Bands of BAND_ROWS output rows, in parallel: each streams the
            // box sum over its rows and the `half` rows on either side
            // (prefix sums local to the band; the bands are fixed, so the
            // bits do not depend on the thread count). The weighted pairs
            // of a row are made as the box sum asks for them, and the
            // output rows are finished at once.
            let band_px = BAND_ROWS * w;
            let eps32 = eps as f32;
            data.par_chunks_mut(band_px)
                .zip(valid.par_chunks_mut(band_px))
                .enumerate()
                .map(|(band, (data, valid))| {
                    let b0 = band * BAND_ROWS;
                    let b1 = (b0 + BAND_ROWS).min(h);
                    let (s0, e0) = (b0.saturating_sub(half), (b1 + half).min(h));
                    let mut best = RowBest::new(w);
                    let mut weight = vec![0f32; w];
                    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
                    boxsum::box_sum2_streamed(
                        w,
                        e0 - s0,
                        half,
                        |r, row| {
                            bins.winners(s0 + r, &mut best);
                            // Branch-free (cells are occupied at random):
                            // empty cells have finite offsets, so the weight
                            // is finite and then masked.
                            // The weights in f32 first (a loop of plain
                            // f32 columns, which vectorises), then the
                            // pairs in f64.
                            for ((s, &fx), &fy) in weight.iter_mut().zip(&best.fx).zip(&best.fy) {
                                *s = 1.0 / (fx * fx + fy * fy + eps32);
                            }
                            for ((o, &z), &s) in row.iter_mut().zip(&best.z).zip(&weight) {
                                let s = f64::from(s);
                                let dv = sign * f64::from(z) - base;
                                *o = if z > f32::NEG_INFINITY {
                                    [s * dv, s]
                                } else {
                                    [0.0; 2]
                                };
                            }
                        },
                        |r, sums| {
                            let o = s0 + r;
                            if (b0..b1).contains(&o) {
                                let span = (o - b0) * w..(o - b0 + 1) * w;
                                let (l, u) =
                                    put_rows(&mut data[span.clone()], &mut valid[span], sums);
                                lo = lo.min(l);
                                hi = hi.max(u);
                            }
                        },
                    );
                    (lo, hi)
                })
                .collect::<Vec<_>>()
                .into_iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), (l, u)| {
                    (a.min(l), b.max(u))
                })
        }
        SplatKernel::InverseDistance { half } => {
            let mut best = RowBest::new(w);
            let mut cells: Vec<Option<Cell>> = Vec::with_capacity(w * h);
            for r in 0..h {
                bins.winners(r, &mut best);
                push_cells(&best, &mut cells);
            }
            let sums = idw(&cells, w, h, half, eps, base);
            put_rows(&mut data, &mut valid, &sums)
        }
    };
    let (lo, hi) = (f64::from(lo), f64::from(hi));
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
    fn points_on_the_fitted_extent_edges_fall_in_the_corner_cells() {
        // Awkward extents (not multiples of the pixel size): the four
        // extreme points must land in the four corner cells.
        let mut s = 77u64;
        let mut u = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..500 {
            let (x0, y0) = (u() * 1e5 - 5e4, u() * 1e5 - 5e4);
            let (x1, y1) = (x0 + 0.1 + u() * 900.0, y0 + 0.1 + u() * 700.0);
            let pts = vec![[x0, y0, 1.0], [x1, y0, 2.0], [x0, y1, 3.0], [x1, y1, 4.0]];
            let (w, h) = (7, 5);
            let p = SplatParams {
                width: w,
                height: h,
                extent: SplatExtent::FitCloud,
                kernel: SplatKernel::Box { half: 0 },
                ..SplatParams::default()
            };
            let m = splat(&pts, &p).unwrap();
            let at = |c: usize, r: usize| m.valid[r * w + c].then(|| m.values.data[r * w + c]);
            // Row 0 is the largest y (north-up).
            assert_eq!(at(0, h - 1), Some(1.0), "{x0} {y0} {x1} {y1}");
            assert_eq!(at(w - 1, h - 1), Some(2.0), "{x0} {y0} {x1} {y1}");
            assert_eq!(at(0, 0), Some(3.0), "{x0} {y0} {x1} {y1}");
            assert_eq!(at(w - 1, 0), Some(4.0), "{x0} {y0} {x1} {y1}");
        }
    }

    /// Our box splat of `pts` on a `w x h` grid equals the naive sum (to
    /// 1e-4) and is valid exactly where the naive sum has support.
    fn assert_box_matches_naive(pts: &[[f64; 3]], w: usize, h: usize, half: usize) {
        let m = splat(pts, &params(w, h, SplatKernel::Box { half })).unwrap();
        let naive = naive_ours(pts, w, h, half as i64, DEFAULT_WEIGHT_EPS);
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

    #[test]
    fn box_splat_matches_naive() {
        let pts = cloud(150, 4);
        for half in [0, 1, 3] {
            assert_box_matches_naive(&pts, 25, 15, half);
        }
    }

    #[test]
    fn bands_and_chunks_match_naive_and_any_thread_count() {
        // 250 rows = 3 bands of BAND_ROWS (96, 96, 58), windows that cross
        // the band edges (and one taller than a band), and more points
        // than one binning chunk.
        const { assert!(250 > 2 * BAND_ROWS) };
        let pts = cloud(400, 9);
        for half in [0, 2, 7, 100] {
            assert_box_matches_naive(&pts, 40, 250, half);
        }
        let many = cloud(BIN_CHUNK * 2 + 1000, 10);
        let p = params(64, 230, SplatKernel::Box { half: 5 });
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let m = pool.install(|| splat(&many, &p)).unwrap();
            (m.values.data.clone(), m.valid.clone(), m.scale_m_per_unit)
        };
        let (a, b) = (run(1), run(2));
        assert!(
            a.0.iter()
                .zip(&b.0)
                .all(|(x, y)| x.to_bits() == y.to_bits())
        );
        assert_eq!((a.1, a.2), (b.1, b.2));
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

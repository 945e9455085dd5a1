//! The two reference depth splats (spec-dataset section 8), reproduced in
//! `f64` with the reference's quirks and summation order, so that they are
//! bit-identical to the numpy reference `benches/reference_depth.py`
//! (`--impl numpy`).
//!
//! Shared binning of both (the "reference expression"): with
//! `u = (x - min x) / (max x - min x)` (0 when the extent is 0),
//! `xn = u * width`, the column is `floor(xn)` clamped to `width - 1` and the
//! in-cell offset is `dx = xn - floor(xn)` in **cell units**, in `[0, 1)`,
//! measured from the cell's lower corner (not its centre: a quirk, so the
//! weight `1/(dx^2+dy^2+1e-6)` favours points near a corner; the point at
//! the maximum has offset 0). Rows likewise from `y`. Heights are
//! normalised `D = (z - min z) / (max z - min z)` (0 when flat). One value
//! per cell: the last point in input order wins.

use super::boxsum::{box_sum_ordered, correlate_ordered};
use crate::{Error, Result};
use skyloc_core::raster::Raster;

/// The reference's additive epsilon (`1e-6`) in weights and denominators.
pub const REFERENCE_EPS: f64 = 1e-6;
/// GTA-UAV depth width.
pub const GTA_WIDTH: usize = 960;
/// GTA-UAV depth height.
pub const GTA_HEIGHT: usize = 540;
/// GTA-UAV box half-width (11 x 11 box).
pub const GTA_HALF_KERNEL: usize = 5;
/// The training loaders' input size (both depth variants).
pub const MODEL_INPUT_SIZE: usize = 384;
/// UAV-VisLoc kernel half-width (13 x 13 kernel).
pub const VISLOC_HALF_KERNEL: usize = 6;
/// Weight of the UAV-VisLoc kernel's centre tap.
pub const VISLOC_CENTRE_WEIGHT: f64 = 1e6;
/// Largest grid side accepted by the splats (memory guard).
pub const MAX_GRID_SIDE: usize = 16_384;

/// Parameters of [`gta_splat`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GtaSplatParams {
    /// Grid columns (960).
    pub width: usize,
    /// Grid rows (540).
    pub height: usize,
    /// Box half-width `h`, box `(2h+1)^2` (5: 11 x 11).
    pub half_kernel: usize,
    /// Divide the box sums by the box area (a mean filter, like
    /// `cv2.blur` / `uniform_filter`) instead of plain sums. Changes the
    /// result only through the `+1e-6` of the denominator. Default `false`
    /// (the spec's plain box sums).
    pub box_mean: bool,
    /// Resize the 16-bit image to `[width, height]` afterwards (the
    /// loader's 384 x 384), see [`resize_bilinear_u16`]; `None` keeps the
    /// grid size (what the reference writes to PNG).
    pub resize: Option<[usize; 2]>,
}

impl Default for GtaSplatParams {
    fn default() -> Self {
        Self {
            width: GTA_WIDTH,
            height: GTA_HEIGHT,
            half_kernel: GTA_HALF_KERNEL,
            box_mean: false,
            resize: None,
        }
    }
}

/// Parameters of [`visloc_splat`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VislocSplatParams {
    /// Grid columns.
    pub width: usize,
    /// Grid rows.
    pub height: usize,
    /// Kernel half-width (6: 13 x 13).
    pub half_kernel: usize,
}

impl Default for VislocSplatParams {
    fn default() -> Self {
        Self {
            width: MODEL_INPUT_SIZE,
            height: MODEL_INPUT_SIZE,
            half_kernel: VISLOC_HALF_KERNEL,
        }
    }
}

pub(crate) fn check_grid(width: usize, height: usize, half: usize) -> Result<()> {
    if width == 0 || height == 0 || width > MAX_GRID_SIDE || height > MAX_GRID_SIDE {
        return Err(Error::params(format!(
            "depth splat: grid {width} x {height} must have sides in 1..={MAX_GRID_SIDE}"
        )));
    }
    if half > MAX_GRID_SIDE {
        return Err(Error::params(format!(
            "depth splat: half kernel {half} exceeds {MAX_GRID_SIDE}"
        )));
    }
    Ok(())
}

fn finite_points(points: &[[f64; 3]]) -> Result<Vec<[f64; 3]>> {
    let pts: Vec<[f64; 3]> = points
        .iter()
        .copied()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .collect();
    if pts.is_empty() {
        return Err(Error::params("depth splat: no finite point"));
    }
    Ok(pts)
}

/// `(min, max)` of one coordinate.
fn range(pts: &[[f64; 3]], k: usize) -> (f64, f64) {
    pts.iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p[k]), hi.max(p[k]))
        })
}

/// `(v - lo) / (hi - lo)`, 0 when `hi == lo`.
fn unit(v: f64, lo: f64, hi: f64) -> f64 {
    if hi > lo { (v - lo) / (hi - lo) } else { 0.0 }
}

/// Cell index and in-cell offset (cell units) of a unit coordinate.
fn bin(u: f64, n: usize) -> (usize, f64) {
    let xn = u * n as f64;
    let f = xn.floor();
    ((f.max(0.0) as usize).min(n - 1), xn - f)
}

/// The GTA-UAV top-down depth map (spec-dataset section 8), as the 16-bit
/// image the reference writes: row `r` covers the `r`-th slice of `y`
/// from the **smallest** `y` (no flip, as the reference; ours is north-up).
///
/// `s = 1/(dx^2 + dy^2 + 1e-6)` per occupied cell (offsets as in the
/// module docs), `depth = box(s*D) / (box(s) + 1e-6)` with zero borders,
/// then `u16 = trunc((depth - min) / (max - min) * 65535)` over the whole
/// grid (all zeros when constant), optionally resized.
pub fn gta_splat(points: &[[f64; 3]], params: &GtaSplatParams) -> Result<Raster<u16>> {
    let depth = gta_depth_f64(points, params)?;
    let (w, h) = (params.width, params.height);
    let (lo, hi) = depth
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let data: Vec<u16> = if hi > lo {
        depth
            .iter()
            .map(|&v| ((v - lo) / (hi - lo) * f64::from(u16::MAX)) as u16)
            .collect()
    } else {
        vec![0; depth.len()]
    };
    let img = Raster::new(w, h, 1, data)?;
    match params.resize {
        Some([rw, rh]) => resize_bilinear_u16(&img, rw, rh),
        None => Ok(img),
    }
}

/// The GTA-UAV depth before quantisation (row-major, `f64`).
pub(crate) fn gta_depth_f64(points: &[[f64; 3]], params: &GtaSplatParams) -> Result<Vec<f64>> {
    let (w, h) = (params.width, params.height);
    check_grid(w, h, params.half_kernel)?;
    let pts = finite_points(points)?;
    let (x0, x1) = range(&pts, 0);
    let (y0, y1) = range(&pts, 1);
    let (z0, z1) = range(&pts, 2);
    let mut s_grid = vec![0.0; w * h];
    let mut d_grid = vec![0.0; w * h];
    for p in &pts {
        let (c, dx) = bin(unit(p[0], x0, x1), w);
        let (r, dy) = bin(unit(p[1], y0, y1), h);
        let i = r * w + c;
        s_grid[i] = 1.0 / (dx * dx + dy * dy + REFERENCE_EPS);
        d_grid[i] = unit(p[2], z0, z1);
    }
    let sd: Vec<f64> = s_grid.iter().zip(&d_grid).map(|(s, d)| s * d).collect();
    let mut num = box_sum_ordered(&sd, w, h, params.half_kernel);
    let mut den = box_sum_ordered(&s_grid, w, h, params.half_kernel);
    if params.box_mean {
        let k = (2 * params.half_kernel + 1) as f64;
        let area = k * k;
        num.iter_mut().for_each(|v| *v /= area);
        den.iter_mut().for_each(|v| *v /= area);
    }
    Ok(num
        .iter()
        .zip(&den)
        .map(|(n, d)| n / (d + REFERENCE_EPS))
        .collect())
}

/// The UAV-VisLoc-MM top-down depth map (spec-dataset section 8), 8-bit.
///
/// Points are rotated by `-yaw_deg` about the origin (`theta =
/// radians(-yaw)`, `x' = cos(theta) x - sin(theta) y`, `y' = sin(theta) x +
/// cos(theta) y`), binned as in the module docs over the rotated extent
/// with rows flipped so that the largest `y'` is row 0 (north-up), one
/// value per cell (last wins), then `depth = conv(valid*D, W) /
/// (conv(valid, W) + 1e-6)` with `W(dy,dx) = 1/(dx^2+dy^2+1e-6)` over
/// `(2h+1)^2` pixel offsets (centre `1e6`) and zero borders, and
/// `u8 = trunc(clip(depth, 0, 1) * 255)`.
pub fn visloc_splat(
    points: &[[f64; 3]],
    yaw_deg: f64,
    params: &VislocSplatParams,
) -> Result<Raster<u8>> {
    let depth = visloc_depth_f64(points, yaw_deg, params)?;
    let data = depth
        .iter()
        .map(|&v| (v.clamp(0.0, 1.0) * f64::from(u8::MAX)) as u8)
        .collect();
    Ok(Raster::new(params.width, params.height, 1, data)?)
}

/// The UAV-VisLoc kernel, row-major `(2h+1)^2`.
pub(crate) fn visloc_kernel(h: usize) -> Vec<f64> {
    let k = 2 * h + 1;
    let mut out = Vec::with_capacity(k * k);
    for ky in 0..k {
        for kx in 0..k {
            let dy = ky as f64 - h as f64;
            let dx = kx as f64 - h as f64;
            out.push(if ky == h && kx == h {
                VISLOC_CENTRE_WEIGHT
            } else {
                1.0 / (dx * dx + dy * dy + REFERENCE_EPS)
            });
        }
    }
    out
}

pub(crate) fn visloc_depth_f64(
    points: &[[f64; 3]],
    yaw_deg: f64,
    params: &VislocSplatParams,
) -> Result<Vec<f64>> {
    let (w, h) = (params.width, params.height);
    check_grid(w, h, params.half_kernel)?;
    if !yaw_deg.is_finite() {
        return Err(Error::params(format!(
            "visloc splat: yaw {yaw_deg} is not finite"
        )));
    }
    let pts = finite_points(points)?;
    let theta = (-yaw_deg).to_radians();
    let (ct, st) = (theta.cos(), theta.sin());
    let rot: Vec<[f64; 3]> = pts
        .iter()
        .map(|p| [ct * p[0] - st * p[1], st * p[0] + ct * p[1], p[2]])
        .collect();
    let (x0, x1) = range(&rot, 0);
    let (y0, y1) = range(&rot, 1);
    let (z0, z1) = range(&rot, 2);
    let mut valid = vec![0.0; w * h];
    let mut d_grid = vec![0.0; w * h];
    for p in &rot {
        let (c, _) = bin(unit(p[0], x0, x1), w);
        let (rb, _) = bin(unit(p[1], y0, y1), h);
        let i = (h - 1 - rb) * w + c;
        valid[i] = 1.0;
        d_grid[i] = unit(p[2], z0, z1);
    }
    let vd: Vec<f64> = valid.iter().zip(&d_grid).map(|(v, d)| v * d).collect();
    let kernel = visloc_kernel(params.half_kernel);
    let num = correlate_ordered(&vd, w, h, &kernel, params.half_kernel);
    let den = correlate_ordered(&valid, w, h, &kernel, params.half_kernel);
    Ok(num
        .iter()
        .zip(&den)
        .map(|(n, d)| n / (d + REFERENCE_EPS))
        .collect())
}

/// Bilinear resize of a 16-bit image with half-pixel centres (the
/// `cv2.INTER_LINEAR` geometry: `src = (dst + 0.5) * in/out - 0.5`, clamped
/// to the image), `f64` arithmetic, rounded half up. Not bit-identical to
/// OpenCV's fixed-point `u16` path (differences of one level are possible);
/// bit-identical to the numpy reference's `resize_bilinear`.
pub fn resize_bilinear_u16(img: &Raster<u16>, width: usize, height: usize) -> Result<Raster<u16>> {
    check_grid(width, height, 0)?;
    if img.bands != 1
        || img.width == 0
        || img.height == 0
        || img.data.len() != img.width * img.height
    {
        return Err(Error::params("resize: need a non-empty one-band image"));
    }
    let axis = |n_in: usize, n_out: usize| -> Vec<(usize, usize, f64)> {
        let scale = n_in as f64 / n_out as f64;
        (0..n_out)
            .map(|i| {
                let s = ((i as f64 + 0.5) * scale - 0.5).max(0.0);
                let i0 = (s.floor() as usize).min(n_in - 1);
                let i1 = (i0 + 1).min(n_in - 1);
                (i0, i1, s - i0 as f64)
            })
            .collect()
    };
    let xs = axis(img.width, width);
    let ys = axis(img.height, height);
    let src = |c: usize, r: usize| f64::from(img.data[r * img.width + c]);
    let mut data = Vec::with_capacity(width * height);
    for &(r0, r1, fy) in &ys {
        for &(c0, c1, fx) in &xs {
            let top = (1.0 - fx) * src(c0, r0) + fx * src(c1, r0);
            let bot = (1.0 - fx) * src(c0, r1) + fx * src(c1, r1);
            let v = (1.0 - fy) * top + fy * bot;
            data.push((v + 0.5).floor().clamp(0.0, f64::from(u16::MAX)) as u16);
        }
    }
    Ok(Raster::new(width, height, 1, data)?)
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
            .map(|_| [u() * 40.0 - 20.0, u() * 30.0 + 5.0, u() * 7.0 - 100.0])
            .collect()
    }

    /// Independent direct implementation of the GTA formula: for every
    /// output pixel, sum over the input points' *final* cells.
    fn gta_direct(pts: &[[f64; 3]], w: usize, h: usize, k: i64) -> Vec<f64> {
        let xmin = pts.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min);
        let xmax = pts.iter().map(|p| p[0]).fold(f64::NEG_INFINITY, f64::max);
        let ymin = pts.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min);
        let ymax = pts.iter().map(|p| p[1]).fold(f64::NEG_INFINITY, f64::max);
        let zmin = pts.iter().map(|p| p[2]).fold(f64::INFINITY, f64::min);
        let zmax = pts.iter().map(|p| p[2]).fold(f64::NEG_INFINITY, f64::max);
        // cell -> (s, D) of the last point
        let mut cells = std::collections::BTreeMap::new();
        for p in pts {
            let xn = (p[0] - xmin) / (xmax - xmin) * w as f64;
            let yn = (p[1] - ymin) / (ymax - ymin) * h as f64;
            let c = (xn.floor() as i64).clamp(0, w as i64 - 1);
            let r = (yn.floor() as i64).clamp(0, h as i64 - 1);
            let dx = xn - xn.floor();
            let dy = yn - yn.floor();
            let s = 1.0 / (dx * dx + dy * dy + 1e-6);
            cells.insert((r, c), (s, (p[2] - zmin) / (zmax - zmin)));
        }
        let mut out = vec![0.0; w * h];
        for r in 0..h as i64 {
            for c in 0..w as i64 {
                let (mut num, mut den) = (0.0, 0.0);
                for (&(rr, cc), &(s, d)) in &cells {
                    if (rr - r).abs() <= k && (cc - c).abs() <= k {
                        num += s * d;
                        den += s;
                    }
                }
                out[(r * w as i64 + c) as usize] = num / (den + 1e-6);
            }
        }
        out
    }

    #[test]
    fn gta_matches_direct_formula() {
        let pts = cloud(300, 1);
        let params = GtaSplatParams {
            width: 24,
            height: 14,
            half_kernel: 2,
            ..GtaSplatParams::default()
        };
        let ours = gta_depth_f64(&pts, &params).unwrap();
        let direct = gta_direct(&pts, 24, 14, 2);
        for (a, b) in ours.iter().zip(&direct) {
            assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
        let img = gta_splat(&pts, &params).unwrap();
        let lo = direct.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = direct.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let mut differ = 0;
        for (q, d) in img.data.iter().zip(&direct) {
            let e = ((d - lo) / (hi - lo) * 65535.0) as i64;
            assert!((i64::from(*q) - e).abs() <= 1);
            differ += usize::from(i64::from(*q) != e);
        }
        assert!(differ <= 2);
        assert!(img.data.contains(&65535) && img.data.contains(&0));
        let small = gta_splat(
            &pts,
            &GtaSplatParams {
                resize: Some([8, 6]),
                ..params
            },
        )
        .unwrap();
        assert_eq!((small.width, small.height), (8, 6));
    }

    #[test]
    fn gta_last_write_wins() {
        // Two points in the same cell: the second one's D must be used.
        let pts = vec![
            [0.0, 0.0, 0.0],
            [10.0, 10.0, 10.0],
            [0.01, 0.01, 7.0],
            [0.02, 0.02, 3.0],
        ];
        let params = GtaSplatParams {
            width: 4,
            height: 4,
            half_kernel: 0,
            ..GtaSplatParams::default()
        };
        let d = gta_depth_f64(&pts, &params).unwrap();
        assert!((d[0] - 0.3).abs() < 1e-6, "{}", d[0]);
        assert!((d[15] - 1.0).abs() < 1e-6);
    }

    fn visloc_direct(pts: &[[f64; 3]], yaw: f64, w: usize, h: usize, k: i64) -> Vec<f64> {
        let t = (-yaw).to_radians();
        let rot: Vec<[f64; 3]> = pts
            .iter()
            .map(|p| {
                [
                    t.cos() * p[0] - t.sin() * p[1],
                    t.sin() * p[0] + t.cos() * p[1],
                    p[2],
                ]
            })
            .collect();
        let f = |k: usize, mx: bool| {
            rot.iter().map(|p| p[k]).fold(
                if mx { f64::NEG_INFINITY } else { f64::INFINITY },
                |a, b| {
                    if mx { a.max(b) } else { a.min(b) }
                },
            )
        };
        let (x0, x1, y0, y1, z0, z1) = (
            f(0, false),
            f(0, true),
            f(1, false),
            f(1, true),
            f(2, false),
            f(2, true),
        );
        let mut cells = std::collections::BTreeMap::new();
        for p in &rot {
            let c = (((p[0] - x0) / (x1 - x0) * w as f64).floor() as i64).min(w as i64 - 1);
            let rb = (((p[1] - y0) / (y1 - y0) * h as f64).floor() as i64).min(h as i64 - 1);
            cells.insert((h as i64 - 1 - rb, c), (p[2] - z0) / (z1 - z0));
        }
        let mut out = vec![0.0; w * h];
        for r in 0..h as i64 {
            for c in 0..w as i64 {
                let (mut num, mut den) = (0.0, 0.0);
                for (&(rr, cc), &d) in &cells {
                    let (dy, dx) = ((rr - r) as f64, (cc - c) as f64);
                    if (rr - r).abs() <= k && (cc - c).abs() <= k {
                        let wgt = if dx == 0.0 && dy == 0.0 {
                            1e6
                        } else {
                            1.0 / (dx * dx + dy * dy + 1e-6)
                        };
                        num += wgt * d;
                        den += wgt;
                    }
                }
                out[(r * w as i64 + c) as usize] = num / (den + 1e-6);
            }
        }
        out
    }

    #[test]
    fn visloc_matches_direct_formula() {
        let pts = cloud(200, 9);
        let params = VislocSplatParams {
            width: 20,
            height: 16,
            half_kernel: 3,
        };
        for yaw in [0.0, 37.5, -120.0] {
            let ours = visloc_depth_f64(&pts, yaw, &params).unwrap();
            let direct = visloc_direct(&pts, yaw, 20, 16, 3);
            for (a, b) in ours.iter().zip(&direct) {
                assert!((a - b).abs() < 1e-9, "yaw {yaw}: {a} vs {b}");
            }
            let img = visloc_splat(&pts, yaw, &params).unwrap();
            for (q, d) in img.data.iter().zip(&direct) {
                let e = (d.clamp(0.0, 1.0) * 255.0) as i64;
                assert!((i64::from(*q) - e).abs() <= 1);
            }
        }
    }

    #[test]
    fn visloc_north_up_rows() {
        // yaw 0: the high point in the north must land in row 0.
        let pts = vec![[0.0, 0.0, 0.0], [0.0, 10.0, 5.0], [10.0, 0.0, 0.0]];
        let params = VislocSplatParams {
            width: 4,
            height: 4,
            half_kernel: 0,
        };
        let img = visloc_splat(&pts, 0.0, &params).unwrap();
        assert_eq!(img.data[0], 254); // 1/(1+1e-6*... ) * 255 truncates to 254
        assert_eq!(img.data[12], 0);
    }

    #[test]
    fn resize_geometry() {
        let img = Raster::new(4, 2, 1, vec![0u16, 100, 200, 300, 0, 100, 200, 300]).unwrap();
        let r = resize_bilinear_u16(&img, 2, 1).unwrap();
        // dst 0 -> src x = 0.5 -> 50; dst 1 -> src x = 2.5 -> 250.
        assert_eq!(r.data, vec![50, 250]);
        let same = resize_bilinear_u16(&img, 4, 2).unwrap();
        assert_eq!(same.data, img.data);
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(gta_splat(&[], &GtaSplatParams::default()).is_err());
        assert!(gta_splat(&[[f64::NAN, 0.0, 0.0]], &GtaSplatParams::default()).is_err());
        let p = GtaSplatParams {
            width: 0,
            ..GtaSplatParams::default()
        };
        assert!(gta_splat(&[[0.0; 3]], &p).is_err());
        assert!(visloc_splat(&[[0.0; 3]], f64::NAN, &VislocSplatParams::default()).is_err());
    }
}

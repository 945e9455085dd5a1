//! Scale- and rotation-invariant keypoints and descriptors: Lowe's SIFT
//! (difference-of-Gaussians extrema refined to sub-pixel and sub-scale,
//! a 36-bin orientation histogram, the 4 x 4 x 8 gradient descriptor),
//! returned as RootSIFT (L1-normalised, square-rooted: unit L2 length, so
//! a dot product is a Hellinger kernel and `2 - 2 dot` the squared
//! distance).
//!
//! Coordinates are pixel centres of the input image (integer = centre of
//! that pixel; x right, y down); a keypoint's `scale` is its blur sigma in
//! input pixels and its `angle` the dominant gradient direction in radians
//! (`atan2(dy, dx)` with y down, in `[0, 2 pi)`).
//!
//! Deterministic: the same image and parameters give the same keypoints in
//! the same order on any thread count (work is split by rows and keypoints,
//! then ordered by response and position).

use crate::gray::{self, Gray};
use crate::{Error, Result};
use rayon::prelude::*;
use std::f32::consts::{PI, TAU};

/// Floats in one descriptor.
pub const DESCRIPTOR_LEN: usize = 128;

/// Spatial cells per side of the descriptor window.
const DESC_CELLS: usize = 4;
/// Orientation bins per descriptor cell.
const DESC_BINS: usize = 8;
/// Width of one descriptor cell in keypoint sigmas.
const DESC_CELL_SIGMAS: f32 = 3.0;
/// Clamp of a normalised descriptor entry before renormalising (Lowe).
const DESC_CLAMP: f32 = 0.2;
/// Bins of the orientation histogram.
const ORI_BINS: usize = 36;
/// Gaussian weight of the orientation window, in keypoint sigmas.
const ORI_SIGMA_FACTOR: f32 = 1.5;
/// Radius of the orientation window in weight sigmas.
const ORI_RADIUS_SIGMAS: f32 = 3.0;
/// A second orientation is kept when its peak reaches this share of the
/// highest.
const ORI_PEAK_RATIO: f32 = 0.8;
/// Pixels at the border of each octave where no extremum is sought.
const BORDER: usize = 5;
/// Sub-pixel refinement steps before a candidate is given up.
const REFINE_STEPS: usize = 5;
/// Blur already in the input image (sigma, pixels), assumed as in Lowe.
const INPUT_BLUR: f32 = 0.5;
/// Smallest octave side, in pixels, worth searching.
const MIN_OCTAVE_SIDE: usize = 2 * BORDER + 6;

/// Settings of the detector and descriptor.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SiftParams {
    /// Scales searched per octave (Lowe: 3).
    pub octave_layers: usize,
    /// Blur of each octave's first scale (Lowe: 1.6).
    pub sigma: f32,
    /// Minimum DoG contrast on `[0, 1]` images, before division by the
    /// layer count (OpenCV's `contrastThreshold`, 0.04). Lower finds more
    /// keypoints in flat, dark or hazy images.
    pub contrast_threshold: f32,
    /// Ratio of principal curvatures above which an extremum is an edge
    /// and dropped (Lowe: 10).
    pub edge_threshold: f32,
    /// Keep at most this many keypoints, strongest first (0: all).
    pub max_features: usize,
    /// Images whose longer side is below this are doubled first (Lowe's
    /// octave -1), which finds the fine keypoints a small map needs.
    pub upsample_below: usize,
    /// Keypoints finer than this sigma (input pixels) are dropped: the
    /// finest scales of a high-resolution frame cannot match a coarser
    /// map. 0 keeps all.
    pub min_scale: f32,
}

impl Default for SiftParams {
    fn default() -> Self {
        Self {
            octave_layers: 3,
            sigma: 1.6,
            contrast_threshold: 0.04,
            edge_threshold: 10.0,
            max_features: 4000,
            upsample_below: 640,
            min_scale: 0.0,
        }
    }
}

impl SiftParams {
    /// Errors when a setting is out of its range.
    pub fn validate(&self) -> Result<()> {
        let ok = (1..=8).contains(&self.octave_layers)
            && self.sigma.is_finite()
            && self.sigma > INPUT_BLUR * 2.0
            && self.contrast_threshold.is_finite()
            && self.contrast_threshold >= 0.0
            && self.edge_threshold.is_finite()
            && self.edge_threshold > 1.0
            && self.min_scale.is_finite()
            && self.min_scale >= 0.0;
        if ok {
            Ok(())
        } else {
            Err(Error::input(format!(
                "SIFT parameters out of range: {self:?} (octave_layers 1-8, sigma > 1, contrast >= 0, edge > 1, min_scale >= 0)"
            )))
        }
    }
}

/// One keypoint.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Keypoint {
    /// Column of the centre (input pixels, pixel-centre convention).
    pub x: f32,
    /// Row of the centre.
    pub y: f32,
    /// Blur sigma at which it was found (input pixels); 0 for a detector
    /// without scales (a learned one).
    pub scale: f32,
    /// Dominant gradient direction (radians, `[0, 2 pi)`, y down).
    pub angle: f32,
    /// Absolute DoG contrast at the refined extremum.
    pub response: f32,
}

/// Keypoints and their descriptors: every descriptor has the same length
/// ([`Features::dim`]: 128 for SIFT, where `descriptors[i * 128..][..128]`
/// is the unit-length RootSIFT of `keypoints[i]`; a learned detector's own
/// size otherwise).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Features {
    /// The keypoints.
    pub keypoints: Vec<Keypoint>,
    /// Row-major descriptors, [`Features::dim`] floats each.
    pub descriptors: Vec<f32>,
}

impl Features {
    /// Number of keypoints.
    pub fn len(&self) -> usize {
        self.keypoints.len()
    }

    /// True when there is none.
    pub fn is_empty(&self) -> bool {
        self.keypoints.is_empty()
    }

    /// Length of one descriptor (0 when there is no keypoint).
    pub fn dim(&self) -> usize {
        self.descriptors
            .len()
            .checked_div(self.keypoints.len())
            .unwrap_or(0)
    }

    /// Whether the keypoints carry a scale and an orientation (SIFT's do;
    /// a learned detector's have `scale == 0`): the rotation / scale vote
    /// and the guided scale test need them.
    pub fn oriented(&self) -> bool {
        self.keypoints.iter().all(|k| k.scale > 0.0)
    }

    /// The descriptor of keypoint `i`.
    pub fn descriptor(&self, i: usize) -> &[f32] {
        let d = self.dim();
        &self.descriptors[i * d..(i + 1) * d]
    }

    /// The features whose index passes `keep`, in order.
    pub fn filter(&self, mut keep: impl FnMut(usize, &Keypoint) -> bool) -> Features {
        let mut out = Features::default();
        for (i, kp) in self.keypoints.iter().enumerate() {
            if keep(i, kp) {
                out.keypoints.push(*kp);
                out.descriptors.extend_from_slice(self.descriptor(i));
            }
        }
        out
    }
}

/// One octave: Gaussian scales and their differences.
struct Octave {
    gauss: Vec<Gray>,
    dog: Vec<Gray>,
    /// Input pixels per octave pixel.
    step: f32,
}

/// An extremum refined in position and scale, before orientation.
#[derive(Clone, Copy)]
struct Extremum {
    octave: usize,
    layer: usize,
    /// Refined position in octave pixels.
    x: f32,
    y: f32,
    /// Sigma in octave pixels.
    sigma: f32,
    response: f32,
}

/// Detect keypoints on `image` (where `mask` is true, when given) and
/// describe them.
pub fn detect(image: &Gray, mask: Option<&[bool]>, params: &SiftParams) -> Result<Features> {
    params.validate()?;
    if mask.is_some_and(|m| m.len() != image.width * image.height) {
        return Err(Error::input("the mask does not match the image size"));
    }
    let upsampled = image.width.max(image.height) < params.upsample_below;
    let (base, pre_blur, first_step) = if upsampled {
        (gray::upsample(image), INPUT_BLUR * 2.0, 0.5)
    } else {
        (image.clone(), INPUT_BLUR, 1.0)
    };
    let base = gray::blur(
        &base,
        (params.sigma * params.sigma - pre_blur * pre_blur)
            .max(0.0)
            .sqrt(),
    );
    let octaves = build_pyramid(base, first_step, params);
    let extrema: Vec<Extremum> = octaves
        .iter()
        .enumerate()
        .flat_map(|(o, oct)| find_extrema(o, oct, params))
        .collect();
    // Orientation (one keypoint per dominant direction).
    let to_input = |oct: &Octave, v: f32| -> f32 {
        if upsampled {
            (v * oct.step * 2.0 + 0.5) / 2.0 - 0.5
        } else {
            v * oct.step
        }
    };
    let mut oriented: Vec<(Extremum, Keypoint)> = extrema
        .par_iter()
        .flat_map_iter(|e| {
            let oct = &octaves[e.octave];
            let g = &oct.gauss[e.layer];
            let kp = Keypoint {
                x: to_input(oct, e.x),
                y: to_input(oct, e.y),
                scale: e.sigma * oct.step,
                angle: 0.0,
                response: e.response,
            };
            orientations(g, e.x, e.y, e.sigma)
                .into_iter()
                .map(move |angle| (*e, Keypoint { angle, ..kp }))
        })
        .filter(|(_, kp)| {
            kp.scale >= params.min_scale && mask.is_none_or(|m| inside_mask(image, m, kp))
        })
        .collect();
    oriented.sort_by(|a, b| {
        b.1.response
            .total_cmp(&a.1.response)
            .then(a.1.y.total_cmp(&b.1.y))
            .then(a.1.x.total_cmp(&b.1.x))
            .then(a.1.scale.total_cmp(&b.1.scale))
            .then(a.1.angle.total_cmp(&b.1.angle))
    });
    if params.max_features > 0 {
        oriented.truncate(params.max_features);
    }
    let descriptors: Vec<f32> = oriented
        .par_iter()
        .flat_map_iter(|(e, kp)| {
            let g = &octaves[e.octave].gauss[e.layer];
            describe(g, e.x, e.y, e.sigma, kp.angle)
        })
        .collect();
    Ok(Features {
        keypoints: oriented.into_iter().map(|(_, kp)| kp).collect(),
        descriptors,
    })
}

/// The mask holds over the keypoint's support: its centre and eight points
/// on a circle of three sigmas.
fn inside_mask(image: &Gray, mask: &[bool], kp: &Keypoint) -> bool {
    let r = ORI_RADIUS_SIGMAS * kp.scale;
    (0..=8).all(|i| {
        let (dx, dy) = if i == 0 {
            (0.0, 0.0)
        } else {
            let a = i as f32 * TAU / 8.0;
            (r * a.cos(), r * a.sin())
        };
        let (x, y) = ((kp.x + dx).round(), (kp.y + dy).round());
        x >= 0.0
            && y >= 0.0
            && (x as usize) < image.width
            && (y as usize) < image.height
            && mask[y as usize * image.width + x as usize]
    })
}

fn build_pyramid(base: Gray, first_step: f32, params: &SiftParams) -> Vec<Octave> {
    let n = params.octave_layers;
    let k = 2f32.powf(1.0 / n as f32);
    // Incremental blurs from scale i-1 to i within an octave.
    let incr: Vec<f32> = (1..n + 3)
        .map(|i| {
            let prev = params.sigma * k.powi(i as i32 - 1);
            let total = prev * k;
            (total * total - prev * prev).sqrt()
        })
        .collect();
    let mut octaves = Vec::new();
    let mut first = base;
    let mut step = first_step;
    while first.width.min(first.height) >= MIN_OCTAVE_SIDE {
        let mut gauss = vec![first];
        for s in &incr {
            let next = gray::blur(gauss.last().unwrap_or_else(|| unreachable!()), *s);
            gauss.push(next);
        }
        let dog: Vec<Gray> = gauss
            .windows(2)
            .map(|w| Gray {
                width: w[0].width,
                height: w[0].height,
                data: w[1]
                    .data
                    .iter()
                    .zip(&w[0].data)
                    .map(|(b, a)| b - a)
                    .collect(),
            })
            .collect();
        first = gray::downsample(&gauss[n]);
        octaves.push(Octave { gauss, dog, step });
        step *= 2.0;
    }
    octaves
}

fn find_extrema(o: usize, oct: &Octave, params: &SiftParams) -> Vec<Extremum> {
    let n = params.octave_layers;
    let threshold = 0.5 * params.contrast_threshold / n as f32;
    let (w, h) = (oct.dog[0].width, oct.dog[0].height);
    (1..=n)
        .flat_map(|layer| (BORDER..h - BORDER).map(move |y| (layer, y)))
        .collect::<Vec<_>>()
        .into_par_iter()
        .flat_map_iter(|(layer, y)| {
            let (prev, cur, next) = (&oct.dog[layer - 1], &oct.dog[layer], &oct.dog[layer + 1]);
            let mut found = Vec::new();
            for x in BORDER..w - BORDER {
                let v = cur.at(x, y);
                if v.abs() <= threshold || !is_extremum(prev, cur, next, x, y, v) {
                    continue;
                }
                if let Some(e) = refine(oct, o, layer, x, y, params) {
                    found.push(e);
                }
            }
            found
        })
        .collect()
}

fn is_extremum(prev: &Gray, cur: &Gray, next: &Gray, x: usize, y: usize, v: f32) -> bool {
    let greater = v > 0.0;
    for img in [prev, cur, next] {
        for yy in y - 1..=y + 1 {
            for xx in x - 1..=x + 1 {
                let s = img.at(xx, yy);
                let same = std::ptr::eq(img, cur) && xx == x && yy == y;
                if same {
                    continue;
                }
                if (greater && s >= v) || (!greater && s <= v) {
                    return false;
                }
            }
        }
    }
    true
}

/// Solve the 3 x 3 system `h x = b` by Cramer's rule; `None` when singular.
fn solve3(h: [[f32; 3]; 3], b: [f32; 3]) -> Option<[f32; 3]> {
    let det = |m: [[f32; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(h);
    if d.abs() < f32::EPSILON * 1e-3 || !d.is_finite() {
        return None;
    }
    let mut out = [0.0; 3];
    for (c, o) in out.iter_mut().enumerate() {
        let mut m = h;
        for r in 0..3 {
            m[r][c] = b[r];
        }
        *o = det(m) / d;
    }
    Some(out)
}

fn refine(
    oct: &Octave,
    o: usize,
    mut layer: usize,
    mut x: usize,
    mut y: usize,
    params: &SiftParams,
) -> Option<Extremum> {
    let n = params.octave_layers;
    let (w, h) = (oct.dog[0].width, oct.dog[0].height);
    let mut offset = [0.0f32; 3];
    let mut grad = [0.0f32; 3];
    let mut hess = [[0.0f32; 3]; 3];
    let mut converged = false;
    for _ in 0..REFINE_STEPS {
        let (p, c, nx) = (&oct.dog[layer - 1], &oct.dog[layer], &oct.dog[layer + 1]);
        let v2 = 2.0 * c.at(x, y);
        grad = [
            0.5 * (c.at(x + 1, y) - c.at(x - 1, y)),
            0.5 * (c.at(x, y + 1) - c.at(x, y - 1)),
            0.5 * (nx.at(x, y) - p.at(x, y)),
        ];
        let dxx = c.at(x + 1, y) + c.at(x - 1, y) - v2;
        let dyy = c.at(x, y + 1) + c.at(x, y - 1) - v2;
        let dss = nx.at(x, y) + p.at(x, y) - v2;
        let dxy = 0.25
            * (c.at(x + 1, y + 1) - c.at(x - 1, y + 1) - c.at(x + 1, y - 1) + c.at(x - 1, y - 1));
        let dxs = 0.25 * (nx.at(x + 1, y) - nx.at(x - 1, y) - p.at(x + 1, y) + p.at(x - 1, y));
        let dys = 0.25 * (nx.at(x, y + 1) - nx.at(x, y - 1) - p.at(x, y + 1) + p.at(x, y - 1));
        hess = [[dxx, dxy, dxs], [dxy, dyy, dys], [dxs, dys, dss]];
        let step = solve3(hess, [-grad[0], -grad[1], -grad[2]])?;
        offset = step;
        if step.iter().all(|v| v.abs() < 0.5) {
            converged = true;
            break;
        }
        if step.iter().any(|v| v.abs() > (w.max(h)) as f32) {
            return None;
        }
        let nx_ = x as f32 + step[0].round();
        let ny_ = y as f32 + step[1].round();
        let nl = layer as f32 + step[2].round();
        if nl < 1.0
            || nl > n as f32
            || nx_ < BORDER as f32
            || nx_ >= (w - BORDER) as f32
            || ny_ < BORDER as f32
            || ny_ >= (h - BORDER) as f32
        {
            return None;
        }
        (x, y, layer) = (nx_ as usize, ny_ as usize, nl as usize);
    }
    if !converged {
        return None;
    }
    let c = &oct.dog[layer];
    let contrast =
        c.at(x, y) + 0.5 * (grad[0] * offset[0] + grad[1] * offset[1] + grad[2] * offset[2]);
    if contrast.abs() * (n as f32) < params.contrast_threshold {
        return None;
    }
    let (dxx, dyy, dxy) = (hess[0][0], hess[1][1], hess[0][1]);
    let trace = dxx + dyy;
    let det = dxx * dyy - dxy * dxy;
    let e = params.edge_threshold;
    if det <= 0.0 || trace * trace * e >= (e + 1.0) * (e + 1.0) * det {
        return None;
    }
    Some(Extremum {
        octave: o,
        layer,
        x: x as f32 + offset[0],
        y: y as f32 + offset[1],
        sigma: params.sigma * 2f32.powf((layer as f32 + offset[2]) / n as f32),
        response: contrast.abs(),
    })
}

/// `atan2(y, x)` in `[0, 2 pi)` by a 9th-order minimax polynomial on the
/// octant (largest error 1e-5 rad): orientation bins are 10 and 45 degrees
/// wide, and libm's `atan2f` was the detector's largest single cost.
#[inline]
fn fast_atan2(y: f32, x: f32) -> f32 {
    let (ax, ay) = (x.abs(), y.abs());
    let (num, den) = if ax >= ay { (ay, ax) } else { (ax, ay) };
    if den == 0.0 {
        return 0.0;
    }
    let t = num / den;
    let t2 = t * t;
    let mut a = t
        * (0.999_866
            + t2 * (-0.330_299_5 + t2 * (0.180_141 + t2 * (-0.085_133 + t2 * 0.020_835_1))));
    if ay > ax {
        a = std::f32::consts::FRAC_PI_2 - a;
    }
    if x < 0.0 {
        a = PI - a;
    }
    if y < 0.0 {
        a = TAU - a;
    }
    if a >= TAU { 0.0 } else { a }
}

/// Central-difference gradient `(dx, dy)` at an inner pixel.
#[inline]
fn gradient(g: &Gray, x: usize, y: usize) -> (f32, f32) {
    (
        g.at(x + 1, y) - g.at(x - 1, y),
        g.at(x, y + 1) - g.at(x, y - 1),
    )
}

/// Dominant gradient directions around `(x, y)` (octave pixels).
fn orientations(g: &Gray, x: f32, y: f32, sigma: f32) -> Vec<f32> {
    let sw = ORI_SIGMA_FACTOR * sigma;
    let radius = (ORI_RADIUS_SIGMAS * sw).round() as isize;
    let (cx, cy) = (x.round() as isize, y.round() as isize);
    let mut hist = [0.0f32; ORI_BINS];
    let denom = -1.0 / (2.0 * sw * sw);
    let weights: Vec<f32> = (0..=(2 * radius * radius) as usize)
        .map(|r2| (r2 as f32 * denom).exp())
        .collect();
    for dy in -radius..=radius {
        let py = cy + dy;
        if py < 1 || py >= g.height as isize - 1 {
            continue;
        }
        for dx in -radius..=radius {
            let px = cx + dx;
            if px < 1 || px >= g.width as isize - 1 {
                continue;
            }
            let (gx, gy) = gradient(g, px as usize, py as usize);
            let mag = (gx * gx + gy * gy).sqrt();
            let wgt = weights[(dx * dx + dy * dy) as usize];
            let ang = fast_atan2(gy, gx);
            let bin = ((ang * ORI_BINS as f32 / TAU).round() as usize) % ORI_BINS;
            hist[bin] += wgt * mag;
        }
    }
    // Smooth with [1 4 6 4 1] / 16, circularly.
    let at = |i: isize| hist[i.rem_euclid(ORI_BINS as isize) as usize];
    let smooth: Vec<f32> = (0..ORI_BINS as isize)
        .map(|i| {
            (at(i - 2) + at(i + 2)) / 16.0
                + (at(i - 1) + at(i + 1)) * 4.0 / 16.0
                + at(i) * 6.0 / 16.0
        })
        .collect();
    let max = smooth.iter().copied().fold(0.0f32, f32::max);
    if max <= 0.0 {
        return Vec::new();
    }
    let mut out = Vec::new();
    for i in 0..ORI_BINS {
        let l = smooth[(i + ORI_BINS - 1) % ORI_BINS];
        let r = smooth[(i + 1) % ORI_BINS];
        let c = smooth[i];
        if c > l && c > r && c >= ORI_PEAK_RATIO * max {
            let offset = 0.5 * (l - r) / (l - 2.0 * c + r);
            let bin = i as f32 + offset;
            out.push((bin * TAU / ORI_BINS as f32).rem_euclid(TAU));
        }
    }
    out
}

/// The 4 x 4 x 8 descriptor at `(x, y)` (octave pixels), RootSIFT-normalised.
fn describe(g: &Gray, x: f32, y: f32, sigma: f32, angle: f32) -> [f32; DESCRIPTOR_LEN] {
    let d = DESC_CELLS as f32;
    let cell = DESC_CELL_SIGMAS * sigma;
    let max_radius = ((g.width * g.width + g.height * g.height) as f32).sqrt();
    let radius = (cell * std::f32::consts::SQRT_2 * (d + 1.0) * 0.5)
        .round()
        .min(max_radius) as isize;
    let (cos_t, sin_t) = (angle.cos() / cell, angle.sin() / cell);
    let bins_per_rad = DESC_BINS as f32 / TAU;
    let exp_scale = -1.0 / (d * d * 0.5);
    // Histogram with a margin cell on each side for the trilinear spill.
    const SIDE: usize = DESC_CELLS + 2;
    let mut hist = [0.0f32; SIDE * SIDE * (DESC_BINS + 2)];
    let (cx, cy) = (x.round() as isize, y.round() as isize);
    let weights: Vec<f32> = (0..=(2 * radius * radius) as usize)
        .map(|r2| (r2 as f32 / (cell * cell) * exp_scale).exp())
        .collect();
    for i in -radius..=radius {
        let py = cy + i;
        if py < 1 || py >= g.height as isize - 1 {
            continue;
        }
        for j in -radius..=radius {
            let px = cx + j;
            if px < 1 || px >= g.width as isize - 1 {
                continue;
            }
            // Offsets rotated by -angle, in cell units.
            let (jf, if_) = (j as f32, i as f32);
            let c_rot = jf * cos_t + if_ * sin_t;
            let r_rot = -jf * sin_t + if_ * cos_t;
            let rbin = r_rot + d / 2.0 - 0.5;
            let cbin = c_rot + d / 2.0 - 0.5;
            if rbin <= -1.0 || rbin >= d || cbin <= -1.0 || cbin >= d {
                continue;
            }
            let (gx, gy) = gradient(g, px as usize, py as usize);
            let mag = (gx * gx + gy * gy).sqrt();
            // The weight depends on the squared radius only (rotation keeps
            // it): one table entry per integer i^2 + j^2.
            let wgt = weights[(i * i + j * j) as usize];
            let mut ori = fast_atan2(gy, gx) - angle;
            if ori < 0.0 {
                ori += TAU;
            }
            let obin = ori * bins_per_rad;
            // rbin, cbin > -1 and obin >= 0: truncation of the shifted value
            // is the floor.
            let (r1, c1, o0) = ((rbin + 1.0) as usize, (cbin + 1.0) as usize, obin as usize);
            let (fr, fc, fo) = (
                rbin + 1.0 - r1 as f32,
                cbin + 1.0 - c1 as f32,
                obin - o0 as f32,
            );
            let v = mag * wgt;
            let (r0, c0) = (r1, c1);
            let o0 = o0 % DESC_BINS;
            for (dr, wr) in [(0, 1.0 - fr), (1, fr)] {
                for (dc, wc) in [(0, 1.0 - fc), (1, fc)] {
                    for (dob, wo) in [(0, 1.0 - fo), (1, fo)] {
                        let idx = ((r0 + dr) * SIDE + c0 + dc) * (DESC_BINS + 2) + o0 + dob;
                        hist[idx] += v * wr * wc * wo;
                    }
                }
            }
        }
    }
    let mut out = [0.0f32; DESCRIPTOR_LEN];
    for r in 0..DESC_CELLS {
        for c in 0..DESC_CELLS {
            let base = ((r + 1) * SIDE + c + 1) * (DESC_BINS + 2);
            for k in 0..DESC_BINS {
                // Bin DESC_BINS wraps onto 0.
                let mut v = hist[base + k];
                if k == 0 {
                    v += hist[base + DESC_BINS];
                }
                out[(r * DESC_CELLS + c) * DESC_BINS + k] = v;
            }
            // Bin DESC_BINS + 1 receives nothing: o0 + 1 <= DESC_BINS.
        }
    }
    let norm = out.iter().map(|v| v * v).sum::<f32>().sqrt();
    if norm > 0.0 {
        let clamp = DESC_CLAMP * norm;
        out.iter_mut().for_each(|v| *v = v.min(clamp));
    }
    let l1: f32 = out.iter().sum();
    if l1 > 0.0 {
        out.iter_mut().for_each(|v| *v = (*v / l1).sqrt());
    }
    out
}

/// The keypoint angle difference `b - a` in `(-pi, pi]`.
pub fn angle_difference(a: f32, b: f32) -> f32 {
    let d = (b - a).rem_euclid(TAU);
    if d > PI { d - TAU } else { d }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic texture of blobs and bars, `scale` pixels per unit.
    pub(crate) fn texture(w: usize, h: usize, seed: u64) -> Gray {
        let mut s = seed;
        let mut next = || {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f32 / (1u64 << 53) as f32
        };
        let blobs: Vec<[f32; 4]> = (0..(w * h / 300).max(20))
            .map(|_| {
                [
                    next() * w as f32,
                    next() * h as f32,
                    2.0 + 8.0 * next(),
                    next() - 0.5,
                ]
            })
            .collect();
        let mut g = Gray::zeros(w, h);
        for y in 0..h {
            for x in 0..w {
                let mut v = 0.5f32;
                for b in &blobs {
                    let d2 = (x as f32 - b[0]).powi(2) + (y as f32 - b[1]).powi(2);
                    if d2 < 9.0 * b[2] * b[2] {
                        v += b[3] * (-d2 / (2.0 * b[2] * b[2])).exp();
                    }
                }
                g.data[y * w + x] = v.clamp(0.0, 1.0);
            }
        }
        g
    }

    #[test]
    fn finds_a_blob_at_its_centre_and_scale() {
        let mut g = Gray::zeros(64, 64);
        let s = 4.0f32;
        for y in 0..64 {
            for x in 0..64 {
                let d2 = (x as f32 - 30.3).powi(2) + (y as f32 - 33.6).powi(2);
                g.data[y * 64 + x] = (-d2 / (2.0 * s * s)).exp();
            }
        }
        let f = detect(&g, None, &SiftParams::default()).unwrap();
        let best = f.keypoints[0];
        assert!(
            (best.x - 30.3).abs() < 0.3 && (best.y - 33.6).abs() < 0.3,
            "{best:?}"
        );
        // The scale-normalised Laplacian of a Gaussian blob of sigma s peaks
        // at sigma = s; the difference of Gaussians comes within 15 %.
        assert!((best.scale / s - 1.0).abs() < 0.15, "{best:?}");
        let d = f.descriptor(0);
        let n: f32 = d.iter().map(|v| v * v).sum();
        assert!((n - 1.0).abs() < 1e-4);
    }

    #[test]
    fn detection_is_deterministic_and_rotation_invariant() {
        let g = texture(240, 240, 3);
        let p = SiftParams::default();
        let a = detect(&g, None, &p).unwrap();
        let b = detect(&g, None, &p).unwrap();
        assert_eq!(a, b);
        assert!(a.len() > 50, "{}", a.len());
        // Rotate by 90 degrees: (x, y) -> (h - 1 - y, x).
        let mut r = Gray::zeros(240, 240);
        for y in 0..240 {
            for x in 0..240 {
                r.data[x * 240 + (239 - y)] = g.at(x, y);
            }
        }
        let b = detect(&r, None, &p).unwrap();
        // A keypoint is repeated when the rotated image has one at the
        // rotated position and scale, turned by 90 degrees, with nearly
        // the same descriptor.
        let n = a.len().min(100);
        let repeated = a.keypoints[..n]
            .iter()
            .enumerate()
            .filter(|(i, ka)| {
                let (ex, ey) = (239.0 - ka.y, ka.x);
                (0..b.len()).any(|j| {
                    let kb = b.keypoints[j];
                    let d: f32 = a
                        .descriptor(*i)
                        .iter()
                        .zip(b.descriptor(j))
                        .map(|(u, v)| u * v)
                        .sum();
                    (kb.x - ex).abs() < 1.0
                        && (kb.y - ey).abs() < 1.0
                        && (kb.scale / ka.scale - 1.0).abs() < 0.2
                        && angle_difference(ka.angle + PI / 2.0, kb.angle).abs() < 0.15
                        && d > 0.9
                })
            })
            .count();
        assert!(
            repeated * 10 >= n * 8,
            "{repeated} of {n} repeated after a 90-degree turn"
        );
    }

    #[test]
    fn fast_atan2_matches_libm() {
        for i in 0..3600 {
            let a = i as f32 * TAU / 3600.0;
            for r in [1e-3f32, 1.0, 250.0] {
                let (y, x) = (r * a.sin(), r * a.cos());
                let want = y.atan2(x).rem_euclid(TAU);
                let d = angle_difference(want, fast_atan2(y, x)).abs();
                assert!(d < 2e-5, "{a}: {d}");
                assert!((0.0..TAU).contains(&fast_atan2(y, x)));
            }
        }
        assert_eq!(fast_atan2(0.0, 0.0), 0.0);
    }

    #[test]
    fn masked_out_regions_give_no_keypoints() {
        let g = texture(120, 120, 5);
        let mask: Vec<bool> = (0..120 * 120).map(|i| i % 120 < 60).collect();
        let f = detect(&g, Some(&mask), &SiftParams::default()).unwrap();
        assert!(!f.is_empty());
        assert!(f.keypoints.iter().all(|k| k.x < 60.0));
        assert!(detect(&g, Some(&mask[1..]), &SiftParams::default()).is_err());
    }
}

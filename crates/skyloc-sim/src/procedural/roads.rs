//! The main-road network: a few meandering polylines across the map, with a
//! coarse grid index so that a point query touches only nearby segments.

use super::noise::SplitMix;

/// Side of one index cell, metres.
const INDEX_CELL_M: f64 = 64.0;
/// Length of one polyline step, metres.
const STEP_M: f64 = 40.0;
/// Standard heading change per step, radians.
const HEADING_JITTER: f64 = 0.12;
/// Largest deviation of the heading from the road's general direction.
const MAX_HEADING_DEV: f64 = 0.45;
/// Road width range, metres.
const WIDTH_RANGE_M: (f64, f64) = (9.0, 14.0);

/// One straight piece of a main road.
#[derive(Debug, Clone)]
pub(crate) struct Segment {
    a: [f64; 2],
    d: [f64; 2],
    len: f64,
    /// Distance along the road at `a`.
    s0: f64,
    /// Half the road width.
    pub(crate) half_width: f64,
}

/// The nearest main road to a point.
#[derive(Debug, Clone, Copy)]
pub(crate) struct RoadHit {
    /// Distance to the centre line.
    pub(crate) dist: f64,
    /// Distance along the road (for dashes).
    pub(crate) along: f64,
    /// Half the road width.
    pub(crate) half_width: f64,
}

/// Main roads with their cell index.
#[derive(Debug, Clone)]
pub(crate) struct RoadNet {
    segments: Vec<Segment>,
    cells: Vec<Vec<u32>>,
    origin: [f64; 2],
    nx: usize,
    ny: usize,
}

impl RoadNet {
    /// Roads across `[min, max]` about every `spacing` metres in each
    /// direction (none when `spacing` is infinite).
    pub(crate) fn generate(seed: u64, min: [f64; 2], max: [f64; 2], spacing: f64) -> Self {
        let margin = 2.0 * STEP_M;
        let origin = [min[0] - margin, min[1] - margin];
        let nx = (((max[0] - min[0]) + 2.0 * margin) / INDEX_CELL_M)
            .ceil()
            .max(1.0) as usize;
        let ny = (((max[1] - min[1]) + 2.0 * margin) / INDEX_CELL_M)
            .ceil()
            .max(1.0) as usize;
        let mut net = RoadNet {
            segments: Vec::new(),
            cells: vec![Vec::new(); nx * ny],
            origin,
            nx,
            ny,
        };
        if !spacing.is_finite() {
            return net;
        }
        let mut rng = SplitMix(seed ^ 0x0AD5_0AD5);
        for axis in 0..2 {
            // axis 0: roads running east-west, spread along y.
            let across = 1 - axis;
            let span = max[across] - min[across];
            let n = (span / spacing).round().max(1.0) as usize;
            for k in 0..n {
                let offset = min[across] + (k as f64 + rng.range(0.25, 0.75)) * span / n as f64;
                let base = if axis == 0 {
                    0.0
                } else {
                    std::f64::consts::FRAC_PI_2
                };
                let mut p = [0.0; 2];
                p[axis] = min[axis] - margin;
                p[across] = offset;
                let half_width = 0.5 * rng.range(WIDTH_RANGE_M.0, WIDTH_RANGE_M.1);
                let mut dev: f64 = rng.range(-0.2, 0.2);
                let mut s = 0.0;
                while p[axis] < max[axis] + margin {
                    dev = (dev + HEADING_JITTER * rng.range(-1.0, 1.0))
                        .clamp(-MAX_HEADING_DEV, MAX_HEADING_DEV);
                    let h = base + dev;
                    let d = [h.cos(), h.sin()];
                    let q = [p[0] + STEP_M * d[0], p[1] + STEP_M * d[1]];
                    net.push(Segment {
                        a: p,
                        d,
                        len: STEP_M,
                        s0: s,
                        half_width,
                    });
                    s += STEP_M;
                    p = q;
                }
            }
        }
        net
    }

    fn push(&mut self, seg: Segment) {
        let reach = seg.half_width + 1.0;
        let b = [seg.a[0] + seg.d[0] * seg.len, seg.a[1] + seg.d[1] * seg.len];
        let lo = [seg.a[0].min(b[0]) - reach, seg.a[1].min(b[1]) - reach];
        let hi = [seg.a[0].max(b[0]) + reach, seg.a[1].max(b[1]) + reach];
        let id = self.segments.len() as u32;
        let cx0 = self.cell_of(lo[0], 0);
        let cx1 = self.cell_of(hi[0], 0);
        let cy0 = self.cell_of(lo[1], 1);
        let cy1 = self.cell_of(hi[1], 1);
        if let (Some(cx0), Some(cx1), Some(cy0), Some(cy1)) = (cx0, cx1, cy0, cy1) {
            for cy in cy0..=cy1 {
                for cx in cx0..=cx1 {
                    if let Some(c) = self.cells.get_mut(cy * self.nx + cx) {
                        c.push(id);
                    }
                }
            }
        }
        self.segments.push(seg);
    }

    /// Index cell of a coordinate along `axis`, clamped to the grid.
    fn cell_of(&self, v: f64, axis: usize) -> Option<usize> {
        let n = if axis == 0 { self.nx } else { self.ny };
        let c = ((v - self.origin[axis]) / INDEX_CELL_M).floor();
        if !c.is_finite() {
            return None;
        }
        Some(c.clamp(0.0, (n - 1) as f64) as usize)
    }

    /// The nearest road whose surface (plus `extra` metres) covers `(x, y)`.
    pub(crate) fn query(&self, x: f64, y: f64, extra: f64) -> Option<RoadHit> {
        let cx = ((x - self.origin[0]) / INDEX_CELL_M).floor();
        let cy = ((y - self.origin[1]) / INDEX_CELL_M).floor();
        if !(cx >= 0.0 && cy >= 0.0 && cx < self.nx as f64 && cy < self.ny as f64) {
            return None;
        }
        let cell = self.cells.get(cy as usize * self.nx + cx as usize)?;
        let mut best: Option<RoadHit> = None;
        for &id in cell {
            let Some(s) = self.segments.get(id as usize) else {
                continue;
            };
            let (px, py) = (x - s.a[0], y - s.a[1]);
            let t = (px * s.d[0] + py * s.d[1]).clamp(0.0, s.len);
            let (ex, ey) = (px - t * s.d[0], py - t * s.d[1]);
            let dist = ex.hypot(ey);
            if dist <= s.half_width + extra && best.is_none_or(|b| dist < b.dist) {
                best = Some(RoadHit {
                    dist,
                    along: s.s0 + t,
                    half_width: s.half_width,
                });
            }
        }
        best
    }
}

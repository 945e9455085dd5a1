//! Drone-frame to tile pairing by IoU (`spec-dataset.md` §4).
//!
//! IoU = area(footprint ∩ tile) / area(footprint ∪ tile), computed exactly
//! for convex polygons in the **map frame** of the [`TileIndex`] (for the
//! GTA-UAV mosaic: full-resolution satellite pixels, as the reference;
//! IoU is invariant under affine maps, so game, pixel or 0.45-"metre"
//! frames all give the same ratio up to rounding).
//!
//! Candidates: by default a uniform-grid spatial index over the tile bounds
//! finds every tile whose bounds intersect the footprint's bounding box
//! (no tile with a non-zero IoU is missed); [`Candidates::GtaWindow`]
//! reproduces the reference's ±6 tiles around the tile under the camera
//! (which misses tiles of very oblique, far-reaching footprints).
//!
//! Classes: positive `IoU > positive_iou` (strict), semi-positive
//! `semi_iou < IoU <= positive_iou`. A frame with no tile above `semi_iou`
//! is dropped; one with only semi-positives is kept but is not a query.
//! Order: zoom ascending, then x, then y.

use crate::tiles::{TileIndex, TileRecord};
use crate::{Error, Result};
use skyloc_core::polygon::{Polygon, convex_intersection};

/// The reference's positive threshold.
pub const POSITIVE_IOU: f64 = 0.39;
/// The reference's semi-positive threshold.
pub const SEMI_IOU: f64 = 0.14;
/// The reference's candidate window radius, tiles.
pub const GTA_WINDOW_RADIUS: u32 = 6;
/// The weighted-InfoNCE sharpness of the reference.
pub const ALPHA_K: f64 = 5.0;

/// How candidate tiles are found.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Candidates {
    /// Every tile whose bounds intersect the footprint's bounding box
    /// (exhaustive; our default).
    SpatialIndex,
    /// The reference: tiles `x0 - radius ..= min(x0 + radius, cols)` (same
    /// for y, clamped at 0) around the tile `(x0, y0)` under the camera,
    /// found with the reference's `int(p + L - 1) // L - 1` rule in
    /// full-resolution pixels (`L` = integer tile length).
    GtaWindow {
        /// Window radius in tiles (6 in the reference).
        radius: u32,
    },
}

/// Parameters of [`pair_frame`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PairParams {
    /// Positive when `IoU > positive_iou`.
    pub positive_iou: f64,
    /// Semi-positive when `semi_iou < IoU <= positive_iou`.
    pub semi_iou: f64,
    /// Candidate search.
    pub candidates: Candidates,
    /// Zoom levels to pair with; `None` = every zoom of the index.
    pub zooms: Option<Vec<u32>>,
}

impl Default for PairParams {
    fn default() -> Self {
        Self {
            positive_iou: POSITIVE_IOU,
            semi_iou: SEMI_IOU,
            candidates: Candidates::SpatialIndex,
            zooms: None,
        }
    }
}

impl PairParams {
    /// The GTA-UAV compatibility settings: thresholds 0.39 / 0.14, the ±6
    /// window, zooms 4-7.
    ///
    /// One difference remains by design: the reference also computes IoUs
    /// with tiles that have no file (index `2^z`, outside the mosaic, and
    /// the dropped last row / column) and can list them; we pair only with
    /// tiles present in the index (the gallery).
    pub fn gta_uav() -> Self {
        Self {
            candidates: Candidates::GtaWindow {
                radius: GTA_WINDOW_RADIUS,
            },
            zooms: Some(crate::tiles::GTA_ZOOMS.to_vec()),
            ..Self::default()
        }
    }

    /// Checks `0 <= semi_iou <= positive_iou < 1`.
    pub fn validate(&self) -> Result<()> {
        if !(self.semi_iou >= 0.0 && self.semi_iou <= self.positive_iou && self.positive_iou < 1.0)
        {
            return Err(Error::params(format!(
                "pairing: need 0 <= semi_iou ({}) <= positive_iou ({}) < 1",
                self.semi_iou, self.positive_iou
            )));
        }
        Ok(())
    }
}

/// One drone-tile pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TilePair {
    /// Position of the tile in [`TileIndex::tiles`].
    pub tile: usize,
    /// The raw IoU (the stored weight).
    pub iou: f64,
}

/// The pairs of one drone frame, each list ordered by zoom, x, y.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FramePairs {
    /// `IoU > positive_iou`.
    pub positives: Vec<TilePair>,
    /// `semi_iou < IoU <= positive_iou` (only these; see
    /// [`pos_semipos`](Self::pos_semipos) for the file's combined list).
    pub semipositives: Vec<TilePair>,
}

impl FramePairs {
    /// Every tile above `semi_iou` (positives and semi-positives), ordered
    /// by zoom, x, y: the pair file's `pair_pos_semipos_*` lists.
    pub fn pos_semipos(&self, index: &TileIndex) -> Vec<TilePair> {
        let mut v: Vec<TilePair> = self
            .positives
            .iter()
            .chain(&self.semipositives)
            .copied()
            .collect();
        v.sort_by_key(|p| key(index, p.tile));
        v
    }

    /// No tile above `semi_iou`: the frame is dropped.
    pub fn is_dropped(&self) -> bool {
        self.positives.is_empty() && self.semipositives.is_empty()
    }

    /// At least one positive: the frame is a query.
    pub fn is_query(&self) -> bool {
        !self.positives.is_empty()
    }
}

fn key(index: &TileIndex, i: usize) -> (u32, u32, u32, usize) {
    index
        .tiles
        .get(i)
        .map_or((u32::MAX, u32::MAX, u32::MAX, i), |t| (t.zoom, t.x, t.y, i))
}

/// Training weight of a pair (weighted InfoNCE): `sigmoid(k * iou)`
/// (`k = 5` in the reference, [`ALPHA_K`]).
pub fn alpha(iou: f64, k: f64) -> f64 {
    1.0 / (1.0 + (-k * iou).exp())
}

// ---------------------------------------------------------------------------
// IoU
// ---------------------------------------------------------------------------

/// Area of the part of convex CCW polygon `poly` inside the rectangle
/// `[min, max]` (Sutherland–Hodgman on 4 axis half-planes).
fn clip_rect_area(
    poly: &[[f64; 2]],
    min: [f64; 2],
    max: [f64; 2],
    a: &mut Vec<[f64; 2]>,
    b: &mut Vec<[f64; 2]>,
) -> f64 {
    a.clear();
    a.extend_from_slice(poly);
    // (axis, bound, keep_below)
    let planes = [
        (0usize, min[0], false),
        (0, max[0], true),
        (1, min[1], false),
        (1, max[1], true),
    ];
    for (k, v, below) in planes {
        b.clear();
        let n = a.len();
        if n == 0 {
            return 0.0;
        }
        let d = |p: [f64; 2]| if below { p[k] - v } else { v - p[k] };
        let mut prev = a[n - 1];
        let mut dp = d(prev);
        for &cur in a.iter() {
            let dc = d(cur);
            if dc <= 0.0 {
                if dp > 0.0 {
                    let t = dp / (dp - dc);
                    b.push([
                        prev[0] + t * (cur[0] - prev[0]),
                        prev[1] + t * (cur[1] - prev[1]),
                    ]);
                }
                b.push(cur);
            } else if dp <= 0.0 {
                let t = dp / (dp - dc);
                b.push([
                    prev[0] + t * (cur[0] - prev[0]),
                    prev[1] + t * (cur[1] - prev[1]),
                ]);
            }
            prev = cur;
            dp = dc;
        }
        std::mem::swap(a, b);
    }
    shoelace(a).abs()
}

fn shoelace(v: &[[f64; 2]]) -> f64 {
    let n = v.len();
    if n < 3 {
        return 0.0;
    }
    let mut s = 0.0;
    for i in 0..n {
        let p = v[i];
        let q = v[(i + 1) % n];
        s += p[0] * q[1] - q[0] * p[1];
    }
    s / 2.0
}

/// IoU of a convex polygon with a tile.
fn tile_iou(
    fp: &Polygon,
    fp_area: f64,
    t: &TileRecord,
    a: &mut Vec<[f64; 2]>,
    b: &mut Vec<[f64; 2]>,
) -> f64 {
    let (inter, tile_area) = if t.axis_aligned {
        let tb = t.bounds;
        (
            clip_rect_area(&fp.vertices, tb[0], tb[1], a, b),
            (tb[1][0] - tb[0][0]) * (tb[1][1] - tb[0][1]),
        )
    } else {
        let tp = Polygon::new(t.corners.to_vec());
        (convex_intersection(fp, &tp).area(), tp.area())
    };
    let union = fp_area + tile_area - inter;
    if union.is_nan() || union <= 0.0 || !union.is_finite() {
        return 0.0;
    }
    (inter / union).clamp(0.0, 1.0)
}

/// Python-style `int(v)` (truncation) then floor division, as the
/// reference's `int(p + L - 1) // L - 1`.
fn gta_tile_under(p: f64, l: i64) -> i64 {
    let t = (p + (l - 1) as f64).trunc() as i64;
    t.div_euclid(l) - 1
}

/// Pair one drone frame with the tiles of `index`.
///
/// `footprint` (convex, any orientation) and `camera_xy` (the camera's
/// ground position, used only by [`Candidates::GtaWindow`]) are in the
/// index's map frame. Errors on invalid parameters, a footprint that is not
/// a finite polygon of positive area, and `GtaWindow` on an index without
/// regular levels (Web Mercator).
pub fn pair_frame(
    footprint: &Polygon,
    camera_xy: [f64; 2],
    index: &TileIndex,
    params: &PairParams,
) -> Result<FramePairs> {
    params.validate()?;
    let fp = footprint.normalized();
    let fp_area = fp.area();
    if fp.len() < 3 || fp_area.is_nan() || fp_area <= 0.0 || !fp_area.is_finite() {
        return Err(Error::params(format!(
            "pairing: footprint must be a finite polygon of positive area, got {:?}",
            footprint.vertices
        )));
    }
    let Some((bmin, bmax)) = fp.bounding_box() else {
        return Err(Error::params("pairing: empty footprint"));
    };
    let mut zooms: Vec<u32> = match &params.zooms {
        Some(z) => z.clone(),
        None => index.tiles.iter().map(|t| t.zoom).collect(),
    };
    zooms.sort_unstable();
    zooms.dedup();
    let cache = index.cache();
    let mut cands = Vec::new();
    let mut all = Vec::new();
    for z in zooms {
        match params.candidates {
            Candidates::SpatialIndex => cache.grid.query(&index.tiles, z, bmin, bmax, &mut cands),
            Candidates::GtaWindow { radius } => {
                cands.clear();
                let Some(level) = index.level(z) else {
                    if index.levels.is_empty() {
                        return Err(Error::params(
                            "pairing: GtaWindow candidates need a tile index with regular levels (GTA / VisLoc schemes)",
                        ));
                    }
                    continue;
                };
                let Some(px) = index.geo.map_to_pixel(camera_xy[0], camera_xy[1]) else {
                    return Err(Error::params("pairing: singular map transform"));
                };
                if !(px[0].is_finite() && px[1].is_finite()) {
                    return Err(Error::params(format!(
                        "pairing: camera position {camera_xy:?} is not finite"
                    )));
                }
                let lx = (level.tile_src_px[0].floor() as i64).max(1);
                let ly = (level.tile_src_px[1].floor() as i64).max(1);
                let (tx, ty) = (gta_tile_under(px[0], lx), gta_tile_under(px[1], ly));
                let r = i64::from(radius);
                let (x0, x1) = ((tx - r).max(0), (tx + r).min(i64::from(level.cols)));
                let (y0, y1) = ((ty - r).max(0), (ty + r).min(i64::from(level.rows)));
                for x in x0..=x1 {
                    for y in y0..=y1 {
                        if let Some(i) = index.find(z, x as u32, y as u32) {
                            cands.push(i);
                        }
                    }
                }
            }
        }
        all.extend_from_slice(&cands);
    }
    all.sort_by_key(|&i| key(index, i));
    all.dedup();
    let mut out = FramePairs::default();
    let (mut a, mut b) = (Vec::with_capacity(16), Vec::with_capacity(16));
    for i in all {
        let Some(t) = index.tiles.get(i) else {
            continue;
        };
        let iou = tile_iou(&fp, fp_area, t, &mut a, &mut b);
        if iou > params.positive_iou {
            out.positives.push(TilePair { tile: i, iou });
        } else if iou > params.semi_iou {
            out.semipositives.push(TilePair { tile: i, iou });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Rng(skyloc_core::rng::SplitMix64);
    impl Rng {
        fn new(seed: u64) -> Self {
            Self(skyloc_core::rng::SplitMix64::new(seed))
        }
        fn next_u64(&mut self) -> u64 {
            self.0.next_u64()
        }
        fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.0.uniform()
        }
    }

    fn rect(x0: f64, y0: f64, x1: f64, y1: f64) -> Polygon {
        Polygon::axis_aligned_rect([x0, y0], [x1, y1])
    }

    /// A 2 x 2 tile layout at zoom 1 on a 512 px map: tiles of 256 px.
    fn small_index() -> TileIndex {
        TileIndex::gta_layout(512, &[1], false).unwrap()
    }

    #[test]
    fn half_overlap_is_one_third() {
        let idx = small_index();
        // A 256 square shifted by half a tile: overlaps tile (0,0) by half:
        // inter = 128*256, union = 2*256^2 - inter -> 1/3.
        let fp = rect(128.0, 0.0, 384.0, 256.0);
        let p = pair_frame(&fp, [256.0, 128.0], &idx, &PairParams::default()).unwrap();
        assert!(p.positives.is_empty());
        assert_eq!(p.semipositives.len(), 2);
        for s in &p.semipositives {
            assert!((s.iou - 1.0 / 3.0).abs() < 1e-12);
        }
        assert_eq!(idx.tiles[p.semipositives[0].tile].name, "1_0_0_0.png");
        assert_eq!(idx.tiles[p.semipositives[1].tile].name, "1_0_1_0.png");
        assert!(!p.is_dropped() && !p.is_query());
        // Exactly the tile: IoU 1, positive.
        let q = pair_frame(
            &rect(0.0, 0.0, 256.0, 256.0),
            [128.0, 128.0],
            &idx,
            &PairParams::default(),
        )
        .unwrap();
        assert_eq!(q.positives.len(), 1);
        assert!((q.positives[0].iou - 1.0).abs() < 1e-15);
        assert!(q.semipositives.is_empty());
    }

    #[test]
    fn thresholds_are_strict() {
        let idx = small_index();
        let fp = rect(128.0, 0.0, 384.0, 256.0); // IoU exactly 1/3 (up to rounding)
        let iou = 1.0 / 3.0;
        let at = |pos: f64, semi: f64| {
            let params = PairParams {
                positive_iou: pos,
                semi_iou: semi,
                ..Default::default()
            };
            pair_frame(&fp, [0.0, 0.0], &idx, &params).unwrap()
        };
        // IoU > 1/3 - eps: positive; IoU not > 1/3 + eps: not positive.
        assert_eq!(at(iou - 1e-9, 0.1).positives.len(), 2);
        assert_eq!(at(iou + 1e-9, 0.1).positives.len(), 0);
        assert_eq!(at(0.5, iou + 1e-9).semipositives.len(), 0);
        assert!(at(0.5, iou + 1e-9).is_dropped());
        // A square of area 256^2 / 0.39 centred on a tile gives IoU = 0.39
        // exactly in real arithmetic: not positive, semi-positive.
        let s = 256.0 / 0.39f64.sqrt();
        let c = 128.0;
        let fp = rect(c - s / 2.0, c - s / 2.0, c + s / 2.0, c + s / 2.0);
        let big = TileIndex::gta_layout(512, &[1], false).unwrap();
        let inter = 256.0f64 * 256.0;
        let union = s * s;
        let expected = inter / union;
        let p = pair_frame(&fp, [c, c], &big, &PairParams::default()).unwrap();
        let t00 = big.find(1, 0, 0).unwrap();
        let found = p
            .positives
            .iter()
            .chain(&p.semipositives)
            .find(|t| t.tile == t00)
            .unwrap();
        assert!((found.iou - expected).abs() < 1e-12);
        assert_eq!(p.positives.iter().any(|t| t.tile == t00), expected > 0.39);
        assert!(
            PairParams {
                semi_iou: 0.5,
                positive_iou: 0.4,
                ..Default::default()
            }
            .validate()
            .is_err()
        );
    }

    #[test]
    fn alpha_values() {
        assert!((alpha(0.0, ALPHA_K) - 0.5).abs() < 1e-15);
        let e = 1.0 / (1.0 + (-5.0f64 * 0.4).exp());
        assert!((alpha(0.4, ALPHA_K) - e).abs() < 1e-15);
        assert!((alpha(0.4, ALPHA_K) - 0.880_797_077_977_882_3).abs() < 1e-12);
    }

    /// Independent area estimate: the fraction of a fine lattice of points
    /// inside both polygons (point-in-convex-polygon by edge signs).
    fn lattice_iou(a: &Polygon, b: &Polygon, n: usize) -> f64 {
        let (amin, amax) = a.bounding_box().unwrap();
        let (bmin, bmax) = b.bounding_box().unwrap();
        let min = [amin[0].min(bmin[0]), amin[1].min(bmin[1])];
        let max = [amax[0].max(bmax[0]), amax[1].max(bmax[1])];
        let inside = |p: &Polygon, q: [f64; 2]| {
            let v = &p.vertices;
            (0..v.len()).all(|i| {
                let (s, e) = (v[i], v[(i + 1) % v.len()]);
                (e[0] - s[0]) * (q[1] - s[1]) - (e[1] - s[1]) * (q[0] - s[0]) >= 0.0
            })
        };
        let (mut i_n, mut u_n) = (0usize, 0usize);
        for r in 0..n {
            for c in 0..n {
                let q = [
                    min[0] + (c as f64 + 0.5) / n as f64 * (max[0] - min[0]),
                    min[1] + (r as f64 + 0.5) / n as f64 * (max[1] - min[1]),
                ];
                let (ia, ib) = (inside(a, q), inside(b, q));
                if ia && ib {
                    i_n += 1;
                }
                if ia || ib {
                    u_n += 1;
                }
            }
        }
        if u_n == 0 {
            0.0
        } else {
            i_n as f64 / u_n as f64
        }
    }

    fn random_convex(rng: &mut Rng, center: [f64; 2], scale: f64) -> Polygon {
        let n = 3 + (rng.next_u64() % 6) as usize;
        let mut angles: Vec<f64> = (0..n)
            .map(|_| rng.uniform(0.0, std::f64::consts::TAU))
            .collect();
        angles.sort_by(f64::total_cmp);
        let (rx, ry) = (rng.uniform(0.3, 1.0) * scale, rng.uniform(0.3, 1.0) * scale);
        let rot = rng.uniform(0.0, std::f64::consts::TAU);
        let (s, c) = rot.sin_cos();
        Polygon::new(
            angles
                .iter()
                .map(|t| {
                    let (x, y) = (rx * t.cos(), ry * t.sin());
                    [center[0] + c * x - s * y, center[1] + s * x + c * y]
                })
                .collect(),
        )
    }

    #[test]
    fn clipping_matches_lattice_estimate() {
        let idx = small_index();
        let mut rng = Rng::new(7);
        let params = PairParams {
            positive_iou: 0.0,
            semi_iou: 0.0,
            ..Default::default()
        };
        for _ in 0..20 {
            let c = [rng.uniform(0.0, 512.0), rng.uniform(0.0, 512.0)];
            let s = rng.uniform(50.0, 300.0);
            let fp = random_convex(&mut rng, c, s);
            let p = pair_frame(&fp, [0.0, 0.0], &idx, &params).unwrap();
            for t in &idx.tiles {
                let i = idx.find(t.zoom, t.x, t.y).unwrap();
                let got = p
                    .positives
                    .iter()
                    .find(|q| q.tile == i)
                    .map_or(0.0, |q| q.iou);
                let tile = rect(
                    t.bounds[0][0],
                    t.bounds[0][1],
                    t.bounds[1][0],
                    t.bounds[1][1],
                );
                let est = lattice_iou(&fp.normalized(), &tile, 200);
                assert!((got - est).abs() < 0.02, "got {got} est {est}");
                let core = skyloc_core::polygon::iou(&fp, &tile);
                assert!((got - core).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn spatial_index_equals_brute_force() {
        let idx = TileIndex::gta_layout(24576, &[4, 5, 6], true).unwrap();
        let mut rng = Rng::new(11);
        let params = PairParams {
            positive_iou: 0.0,
            semi_iou: 0.0,
            ..Default::default()
        };
        for _ in 0..60 {
            let c = [rng.uniform(-500.0, 25000.0), rng.uniform(-500.0, 25000.0)];
            let s = rng.uniform(100.0, 3000.0);
            let fp = random_convex(&mut rng, c, s);
            let p = pair_frame(&fp, [0.0, 0.0], &idx, &params).unwrap();
            let brute: Vec<(usize, f64)> = idx
                .tiles
                .iter()
                .enumerate()
                .filter_map(|(i, t)| {
                    let tile = rect(
                        t.bounds[0][0],
                        t.bounds[0][1],
                        t.bounds[1][0],
                        t.bounds[1][1],
                    );
                    let v = skyloc_core::polygon::iou(&fp, &tile);
                    (v > 0.0).then_some((i, v))
                })
                .collect();
            let got: Vec<(usize, f64)> = p.positives.iter().map(|t| (t.tile, t.iou)).collect();
            assert_eq!(got.len(), brute.len());
            for (g, b) in got.iter().zip(&brute) {
                assert_eq!(g.0, b.0);
                assert!((g.1 - b.1).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn gta_window_rule() {
        assert_eq!(gta_tile_under(0.5, 1536), -1); // the reference's quirk
        assert_eq!(gta_tile_under(1536.0, 1536), 0);
        assert_eq!(gta_tile_under(1536.5, 1536), 0);
        assert_eq!(gta_tile_under(1537.0, 1536), 1);
        let idx = TileIndex::gta_layout(24576, &[7], false).unwrap();
        // A far-reaching footprint: the window (±6 tiles of 192 px) misses
        // tiles the spatial index finds.
        let fp = rect(1000.0, 1000.0, 5000.0, 1300.0);
        let win = PairParams {
            positive_iou: 0.0,
            semi_iou: 0.0,
            candidates: Candidates::GtaWindow { radius: 6 },
            zooms: None,
        };
        let all = PairParams {
            candidates: Candidates::SpatialIndex,
            ..win.clone()
        };
        let a = pair_frame(&fp, [1100.0, 1100.0], &idx, &win).unwrap();
        let b = pair_frame(&fp, [1100.0, 1100.0], &idx, &all).unwrap();
        assert!(a.positives.len() < b.positives.len());
        // Inside the window both agree.
        for t in &a.positives {
            assert!(b.positives.contains(t));
            let r = &idx.tiles[t.tile];
            // camera tile: int(1100 + 191) // 192 - 1 = 5
            assert!(r.x <= 11 && r.y <= 11);
        }
        // Ordering: zoom, x, y.
        let keys: Vec<_> = b
            .positives
            .iter()
            .map(|t| (idx.tiles[t.tile].x, idx.tiles[t.tile].y))
            .collect();
        let mut sorted = keys.clone();
        sorted.sort();
        assert_eq!(keys, sorted);
    }

    #[test]
    fn bad_footprints() {
        let idx = small_index();
        let p = PairParams::default();
        assert!(pair_frame(&Polygon::empty(), [0.0, 0.0], &idx, &p).is_err());
        let degenerate = Polygon::new(vec![[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]);
        assert!(pair_frame(&degenerate, [0.0, 0.0], &idx, &p).is_err());
        let nan = Polygon::new(vec![[0.0, 0.0], [f64::NAN, 1.0], [2.0, 0.0]]);
        assert!(pair_frame(&nan, [0.0, 0.0], &idx, &p).is_err());
        // Entirely outside the map: dropped, not an error.
        let far = rect(1e6, 1e6, 1e6 + 10.0, 1e6 + 10.0);
        assert!(pair_frame(&far, [0.0, 0.0], &idx, &p).unwrap().is_dropped());
    }
}

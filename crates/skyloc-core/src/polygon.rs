//! Planar polygons: areas, convex hulls, convex clipping and IoU.
//!
//! Used for camera ground footprints and for the footprint-versus-tile IoU
//! of dataset pairing (`spec-dataset.md` §4). Coordinates are those of
//! whatever 2-D frame the caller works in (map metres, satellite pixels);
//! orientation words assume a y-up frame: "counter-clockwise" means positive
//! signed area. In a y-down frame (image rows) the same vertex order looks
//! clockwise on screen, but the algebra is unchanged.

/// A polygon given by its vertices in order, without repeating the first
/// vertex at the end. Edges join consecutive vertices and the last to the
/// first.
///
/// Polygons produced by [`Polygon::convex_hull`], [`Polygon::normalized`],
/// [`Polygon::axis_aligned_rect`] and [`convex_intersection`] are
/// counter-clockwise (positive [`signed_area`](Self::signed_area)) with no
/// repeated consecutive vertices. A polygon built with [`Polygon::new`] is
/// taken as given.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Polygon {
    /// The vertices, in order.
    pub vertices: Vec<[f64; 2]>,
}

/// `(a - o) × (b - o)`: positive when `o → a → b` turns left.
fn orient(o: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// Sutherland–Hodgman step: keep the part of the closed polygon `v` where
/// `dist(x) <= 0`. `dist` must be affine in `x`.
fn clip_by(v: &[[f64; 2]], dist: impl Fn([f64; 2]) -> f64) -> Vec<[f64; 2]> {
    let mut out = Vec::with_capacity(v.len() + 2);
    let Some(&last) = v.last() else {
        return out;
    };
    let mut prev = last;
    let mut dp = dist(prev);
    for &cur in v {
        let dc = dist(cur);
        if dc <= 0.0 {
            if dp > 0.0 {
                out.push(lerp_at(prev, cur, dp, dc));
            }
            out.push(cur);
        } else if dp <= 0.0 {
            out.push(lerp_at(prev, cur, dp, dc));
        }
        prev = cur;
        dp = dc;
    }
    out
}

/// The point where the affine distance crosses zero on `p → q`, given
/// `dp = dist(p)` and `dq = dist(q)` of opposite signs (one may be zero).
fn lerp_at(p: [f64; 2], q: [f64; 2], dp: f64, dq: f64) -> [f64; 2] {
    let t = dp / (dp - dq);
    [p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])]
}

/// Remove consecutive duplicates, including a last vertex equal to the
/// first.
fn dedup_closed(v: &mut Vec<[f64; 2]>) {
    v.dedup();
    while v.len() > 1 && v.first() == v.last() {
        v.pop();
    }
}

impl Polygon {
    /// A polygon with the given vertices, as given (no reordering).
    pub fn new(vertices: Vec<[f64; 2]>) -> Self {
        Self { vertices }
    }

    /// The empty polygon (no vertices, zero area).
    pub fn empty() -> Self {
        Self::default()
    }

    /// The rectangle with opposite corners `min` and `max` (the corners are
    /// sorted per axis, so swapped bounds are accepted), counter-clockwise
    /// from `(min_x, min_y)`.
    pub fn axis_aligned_rect(min: [f64; 2], max: [f64; 2]) -> Self {
        let (x0, x1) = (min[0].min(max[0]), min[0].max(max[0]));
        let (y0, y1) = (min[1].min(max[1]), min[1].max(max[1]));
        Self::new(vec![[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    }

    /// The convex hull of a point set (Andrew's monotone chain), counter-
    /// clockwise, starting at the lowest-x (then lowest-y) point, with
    /// collinear boundary points removed. Non-finite points are ignored.
    ///
    /// Deterministic: the result depends only on the set of points, not on
    /// their order. With fewer than three non-collinear points the result
    /// has 0, 1 or 2 vertices (zero area).
    pub fn convex_hull(points: &[[f64; 2]]) -> Self {
        let mut pts: Vec<[f64; 2]> = points
            .iter()
            .copied()
            .filter(|p| p[0].is_finite() && p[1].is_finite())
            // Normalise -0.0 so that sorting and dedup see one value.
            .map(|p| [p[0] + 0.0, p[1] + 0.0])
            .collect();
        pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
        pts.dedup();
        if pts.len() < 3 {
            return Self::new(pts);
        }
        let mut hull: Vec<[f64; 2]> = Vec::with_capacity(2 * pts.len());
        // Lower hull.
        for &p in &pts {
            while hull.len() >= 2 && orient(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
                hull.pop();
            }
            hull.push(p);
        }
        // Upper hull.
        let lower_len = hull.len() + 1;
        for &p in pts.iter().rev().skip(1) {
            while hull.len() >= lower_len
                && orient(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop(); // the first point again
        Self::new(hull)
    }

    /// Number of vertices.
    pub fn len(&self) -> usize {
        self.vertices.len()
    }

    /// Whether the polygon has no vertices.
    pub fn is_empty(&self) -> bool {
        self.vertices.is_empty()
    }

    /// Signed area (shoelace formula): positive for counter-clockwise
    /// vertex order. Computed relative to the first vertex, so it stays
    /// accurate for polygons far from the origin (e.g. in UTM metres).
    /// Zero for fewer than three vertices.
    pub fn signed_area(&self) -> f64 {
        let Some(&o) = self.vertices.first() else {
            return 0.0;
        };
        let mut twice = 0.0;
        for w in self.vertices.windows(2) {
            let (a, b) = (w[0], w[1]);
            twice += (a[0] - o[0]) * (b[1] - o[1]) - (b[0] - o[0]) * (a[1] - o[1]);
        }
        0.5 * twice
    }

    /// Area (absolute value of [`signed_area`](Self::signed_area)).
    pub fn area(&self) -> f64 {
        self.signed_area().abs()
    }

    /// Perimeter length.
    pub fn perimeter(&self) -> f64 {
        let n = self.vertices.len();
        (0..n)
            .map(|i| {
                let (a, b) = (self.vertices[i], self.vertices[(i + 1) % n]);
                (b[0] - a[0]).hypot(b[1] - a[1])
            })
            .sum()
    }

    /// The area centroid, or `None` when the polygon has zero (or
    /// non-finite) area. For a self-intersecting polygon this is the
    /// centroid of the signed area.
    pub fn centroid(&self) -> Option<[f64; 2]> {
        let o = *self.vertices.first()?;
        let (mut twice_a, mut cx, mut cy) = (0.0, 0.0, 0.0);
        for w in self.vertices.windows(2) {
            let a = [w[0][0] - o[0], w[0][1] - o[1]];
            let b = [w[1][0] - o[0], w[1][1] - o[1]];
            let c = a[0] * b[1] - b[0] * a[1];
            twice_a += c;
            cx += (a[0] + b[0]) * c;
            cy += (a[1] + b[1]) * c;
        }
        if twice_a == 0.0 || !twice_a.is_finite() {
            return None;
        }
        let k = 1.0 / (3.0 * twice_a);
        Some([o[0] + cx * k, o[1] + cy * k])
    }

    /// The mean of the vertices (not the area centroid), or `None` when
    /// empty. GTA-UAV's drone "location" is this mean over the four
    /// footprint corners.
    pub fn vertex_mean(&self) -> Option<[f64; 2]> {
        if self.vertices.is_empty() {
            return None;
        }
        let n = self.vertices.len() as f64;
        let (sx, sy) = self
            .vertices
            .iter()
            .fold((0.0, 0.0), |(sx, sy), v| (sx + v[0], sy + v[1]));
        Some([sx / n, sy / n])
    }

    /// The axis-aligned bounding box `(min, max)`, or `None` when empty.
    pub fn bounding_box(&self) -> Option<([f64; 2], [f64; 2])> {
        let first = *self.vertices.first()?;
        let mut min = first;
        let mut max = first;
        for v in &self.vertices {
            for k in 0..2 {
                min[k] = min[k].min(v[k]);
                max[k] = max[k].max(v[k]);
            }
        }
        Some((min, max))
    }

    /// Whether `p` lies inside the polygon or on its boundary (any simple
    /// polygon, convex or not, either orientation). Points within rounding
    /// error of an edge may be classified either way.
    pub fn contains_point(&self, p: [f64; 2]) -> bool {
        let n = self.vertices.len();
        if n == 0 {
            return false;
        }
        let mut inside = false;
        for i in 0..n {
            let a = self.vertices[i];
            let b = self.vertices[(i + 1) % n];
            // On the segment a-b?
            if orient(a, b, p) == 0.0
                && p[0] >= a[0].min(b[0])
                && p[0] <= a[0].max(b[0])
                && p[1] >= a[1].min(b[1])
                && p[1] <= a[1].max(b[1])
            {
                return true;
            }
            // Crossing number along the ray towards +x.
            if (a[1] > p[1]) != (b[1] > p[1]) {
                let x = a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
                if p[0] < x {
                    inside = !inside;
                }
            }
        }
        inside
    }

    /// Whether the polygon is convex (strictly or with collinear vertices)
    /// and simple, in either orientation. Polygons with fewer than three
    /// distinct vertices or zero area are not convex.
    pub fn is_convex(&self) -> bool {
        let mut v = self.vertices.clone();
        dedup_closed(&mut v);
        let n = v.len();
        if n < 3 || self.area() == 0.0 {
            return false;
        }
        let mut sign = 0.0;
        let mut turning = 0.0;
        for i in 0..n {
            let (a, b, c) = (v[i], v[(i + 1) % n], v[(i + 2) % n]);
            let cr = orient(a, b, c);
            if cr != 0.0 {
                if sign == 0.0 {
                    sign = cr.signum();
                } else if cr.signum() != sign {
                    return false;
                }
            }
            let (e1, e2) = ([b[0] - a[0], b[1] - a[1]], [c[0] - b[0], c[1] - b[1]]);
            turning += (e1[0] * e2[1] - e1[1] * e2[0]).atan2(e1[0] * e2[0] + e1[1] * e2[1]);
        }
        // A simple convex polygon turns exactly once (a star turns twice).
        (turning.abs() - std::f64::consts::TAU).abs() < 1e-6
    }

    /// The same polygon, counter-clockwise, without repeated consecutive
    /// vertices (nor a closing repeat of the first vertex).
    pub fn normalized(&self) -> Self {
        let mut v = self.vertices.clone();
        dedup_closed(&mut v);
        let mut p = Self::new(v);
        if p.signed_area() < 0.0 {
            p.vertices.reverse();
        }
        p
    }

    /// The polygon with every vertex mapped by `f` (e.g. map metres to
    /// satellite pixels). The order is kept; call
    /// [`normalized`](Self::normalized) if `f` may mirror.
    pub fn map(&self, f: impl Fn([f64; 2]) -> [f64; 2]) -> Self {
        Self::new(self.vertices.iter().map(|&v| f(v)).collect())
    }

    /// The part of the polygon in the half-plane `normal · p <= offset`
    /// (one Sutherland–Hodgman step; exact for convex polygons, and for
    /// non-convex ones up to zero-width bridges along the clip line that do
    /// not change the area). Vertex order is preserved; consecutive
    /// duplicates are removed.
    pub fn clip_half_plane(&self, normal: [f64; 2], offset: f64) -> Self {
        let mut v = clip_by(&self.vertices, |p| {
            normal[0] * p[0] + normal[1] * p[1] - offset
        });
        dedup_closed(&mut v);
        Self::new(v)
    }
}

/// The intersection of two convex polygons (Sutherland–Hodgman: `a`
/// clipped by each edge of `b`), counter-clockwise.
///
/// Both inputs may be in either orientation and may contain repeated or
/// collinear vertices. `b` must be convex; `a` should be (for a non-convex
/// `a` the area of the result is still right). Polygons that only touch
/// (along an edge or at a vertex) give a result of zero area, and a result
/// with fewer than three vertices is returned as the empty polygon. An input
/// with zero area gives the empty polygon.
pub fn convex_intersection(a: &Polygon, b: &Polygon) -> Polygon {
    let a = a.normalized();
    let b = b.normalized();
    let (sa, sb) = (a.signed_area(), b.signed_area());
    if a.len() < 3 || b.len() < 3 || sa.is_nan() || sb.is_nan() || sa <= 0.0 || sb <= 0.0 {
        return Polygon::empty();
    }
    let mut out = a.vertices;
    let n = b.vertices.len();
    for i in 0..n {
        let p = b.vertices[i];
        let q = b.vertices[(i + 1) % n];
        // Inside = left of p→q: orient(p, q, x) >= 0, so clip dist = -orient.
        out = clip_by(&out, |x| -orient(p, q, x));
        if out.is_empty() {
            break;
        }
    }
    dedup_closed(&mut out);
    if out.len() < 3 {
        return Polygon::empty();
    }
    let mut poly = Polygon::new(out);
    if poly.signed_area() < 0.0 {
        // Only possible for slivers of rounding size.
        poly.vertices.reverse();
    }
    poly
}

/// Intersection over union of two convex polygons,
/// `area(a ∩ b) / (area(a) + area(b) - area(a ∩ b))`, in `[0, 1]`; 0 when
/// the union has zero area.
pub fn iou(a: &Polygon, b: &Polygon) -> f64 {
    let inter = convex_intersection(a, b).area();
    let union = a.area() + b.area() - inter;
    if !union.is_finite() || union <= 0.0 {
        return 0.0;
    }
    (inter / union).clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use proptest::test_runner::{Config as ProptestConfig, RngSeed};

    /// SplitMix64: a tiny seeded generator for the Monte Carlo tests.
    struct Rng(crate::rng::SplitMix64);
    impl Rng {
        fn new(seed: u64) -> Self {
            Self(crate::rng::SplitMix64::new(seed))
        }
        fn next_u64(&mut self) -> u64 {
            self.0.next_u64()
        }
        fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.0.uniform()
        }
    }

    fn sq(x: f64, y: f64, s: f64) -> Polygon {
        Polygon::axis_aligned_rect([x, y], [x + s, y + s])
    }

    /// A random convex polygon: points on an ellipse at sorted random
    /// angles (convex by construction, independent of `convex_hull`).
    fn random_convex(rng: &mut Rng, n: usize) -> Polygon {
        let (cx, cy) = (rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0));
        let (rx, ry) = (rng.uniform(0.3, 1.5), rng.uniform(0.3, 1.5));
        let rot = rng.uniform(0.0, std::f64::consts::TAU);
        let mut angles: Vec<f64> = (0..n)
            .map(|_| rng.uniform(0.0, std::f64::consts::TAU))
            .collect();
        angles.sort_by(f64::total_cmp);
        let (s, c) = rot.sin_cos();
        Polygon::new(
            angles
                .iter()
                .map(|a| {
                    let (x, y) = (rx * a.cos(), ry * a.sin());
                    [cx + c * x - s * y, cy + s * x + c * y]
                })
                .collect(),
        )
    }

    // ---- An independent intersection: vertex enumeration ----

    /// Whether p is inside or on convex CCW polygon `poly` (half-plane test).
    fn inside_convex(poly: &[[f64; 2]], p: [f64; 2], eps: f64) -> bool {
        let n = poly.len();
        (0..n).all(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) >= -eps
        })
    }

    fn segment_intersection(
        p: [f64; 2],
        p2: [f64; 2],
        q: [f64; 2],
        q2: [f64; 2],
    ) -> Option<[f64; 2]> {
        let r = [p2[0] - p[0], p2[1] - p[1]];
        let s = [q2[0] - q[0], q2[1] - q[1]];
        let den = r[0] * s[1] - r[1] * s[0];
        if den.abs() < 1e-300 {
            return None;
        }
        let qp = [q[0] - p[0], q[1] - p[1]];
        let t = (qp[0] * s[1] - qp[1] * s[0]) / den;
        let u = (qp[0] * r[1] - qp[1] * r[0]) / den;
        ((0.0..=1.0).contains(&t) && (0.0..=1.0).contains(&u))
            .then(|| [p[0] + t * r[0], p[1] + t * r[1]])
    }

    /// Area of the intersection of two convex CCW polygons as the hull of
    /// the vertices of each inside the other plus all edge crossings, with
    /// the hull area from a fan around the angular sort (no shared code).
    fn reference_intersection_area(a: &Polygon, b: &Polygon) -> f64 {
        let (a, b) = (&a.vertices, &b.vertices);
        let mut pts = Vec::new();
        pts.extend(a.iter().copied().filter(|&p| inside_convex(b, p, 1e-12)));
        pts.extend(b.iter().copied().filter(|&p| inside_convex(a, p, 1e-12)));
        for i in 0..a.len() {
            for j in 0..b.len() {
                if let Some(x) =
                    segment_intersection(a[i], a[(i + 1) % a.len()], b[j], b[(j + 1) % b.len()])
                {
                    pts.push(x);
                }
            }
        }
        if pts.len() < 3 {
            return 0.0;
        }
        let n = pts.len() as f64;
        let c = pts
            .iter()
            .fold([0.0, 0.0], |s, p| [s[0] + p[0] / n, s[1] + p[1] / n]);
        pts.sort_by(|p, q| {
            let ap = (p[1] - c[1]).atan2(p[0] - c[0]);
            let aq = (q[1] - c[1]).atan2(q[0] - c[0]);
            ap.total_cmp(&aq)
        });
        let m = pts.len();
        (0..m)
            .map(|i| {
                let (p, q) = (pts[i], pts[(i + 1) % m]);
                0.5 * ((p[0] - c[0]) * (q[1] - c[1]) - (q[0] - c[0]) * (p[1] - c[1]))
            })
            .sum::<f64>()
            .abs()
    }

    /// Fine-grid (midpoint rule) estimate of the intersection area.
    fn grid_intersection_area(a: &Polygon, b: &Polygon, n: usize) -> f64 {
        let (amin, amax) = a.bounding_box().unwrap();
        let (x0, x1, y0, y1) = (amin[0], amax[0], amin[1], amax[1]);
        let (dx, dy) = ((x1 - x0) / n as f64, (y1 - y0) / n as f64);
        let mut count = 0usize;
        for i in 0..n {
            for j in 0..n {
                let p = [x0 + (i as f64 + 0.5) * dx, y0 + (j as f64 + 0.5) * dy];
                if inside_convex(&a.vertices, p, 0.0) && inside_convex(&b.vertices, p, 0.0) {
                    count += 1;
                }
            }
        }
        count as f64 * dx * dy
    }

    #[test]
    fn hand_worked_iou() {
        let a = sq(0.0, 0.0, 1.0);
        // Offset by 0.5 along x: intersection 0.5, union 1.5.
        assert!((iou(&a, &sq(0.5, 0.0, 1.0)) - 1.0 / 3.0).abs() < 1e-15);
        // Offset by 0.5 along both: intersection 0.25, union 1.75.
        assert!((iou(&a, &sq(0.5, 0.5, 1.0)) - 0.25 / 1.75).abs() < 1e-15);
        assert_eq!(iou(&a, &sq(3.0, 0.0, 1.0)), 0.0);
        assert_eq!(iou(&a, &a), 1.0);
        // Contained: 0.25 / 1.
        assert!((iou(&a, &sq(0.25, 0.25, 0.5)) - 0.25).abs() < 1e-15);
        assert!((iou(&sq(0.25, 0.25, 0.5), &a) - 0.25).abs() < 1e-15);
        // Touching along an edge, at a corner.
        assert_eq!(iou(&a, &sq(1.0, 0.0, 1.0)), 0.0);
        assert_eq!(iou(&a, &sq(1.0, 1.0, 1.0)), 0.0);
        // Clockwise input, closing repeat and duplicates are accepted.
        let cw = Polygon::new(vec![
            [0.5, 0.0],
            [0.5, 1.0],
            [0.5, 1.0],
            [1.5, 1.0],
            [1.5, 0.0],
            [0.5, 0.0],
        ]);
        assert!((iou(&a, &cw) - 1.0 / 3.0).abs() < 1e-15);
        // Degenerate inputs.
        assert_eq!(iou(&a, &Polygon::empty()), 0.0);
        let segment = Polygon::new(vec![[0.0, 0.0], [1.0, 1.0]]);
        assert_eq!(iou(&a, &segment), 0.0);
        assert_eq!(iou(&Polygon::empty(), &Polygon::empty()), 0.0);
        // A rotated square (diamond) inscribed in the unit square: area 1/2.
        let diamond = Polygon::new(vec![[0.5, 0.0], [1.0, 0.5], [0.5, 1.0], [0.0, 0.5]]);
        assert!((iou(&a, &diamond) - 0.5).abs() < 1e-15);
        let inter = convex_intersection(&a, &diamond);
        assert!(inter.signed_area() > 0.0);
        assert!((inter.area() - 0.5).abs() < 1e-15);
    }

    #[test]
    fn footprint_like_in_satellite_pixels() {
        // A footprint tilted by 30° against a 1536 px tile, far from the
        // origin: compare against the independent computation.
        let c = [12_000.0, 9_000.0];
        let (s, co) = 30f64.to_radians().sin_cos();
        let half = [700.0, 500.0];
        let fp = Polygon::new(
            [[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]
                .iter()
                .map(|k| {
                    let (x, y) = (k[0] * half[0], k[1] * half[1]);
                    [c[0] + co * x - s * y, c[1] + s * x + co * y]
                })
                .collect(),
        );
        let tile = Polygon::axis_aligned_rect([11_520.0, 8_448.0], [13_056.0, 9_984.0]);
        let inter = convex_intersection(&fp, &tile).area();
        let reference = reference_intersection_area(&fp, &tile);
        assert!((inter - reference).abs() <= 1e-9 * reference);
        let expected_iou = inter / (fp.area() + tile.area() - inter);
        assert!((iou(&fp, &tile) - expected_iou).abs() < 1e-15);
        assert!(iou(&fp, &tile) > 0.39);
    }

    #[test]
    fn random_convex_against_independent_methods() {
        let mut rng = Rng::new(0x0123_4567_89ab_cdef);
        let mut nonempty = 0;
        for case in 0..400 {
            let na = 3 + (rng.next_u64() % 10) as usize;
            let nb = 3 + (rng.next_u64() % 10) as usize;
            let a = random_convex(&mut rng, na).normalized();
            let b = random_convex(&mut rng, nb).normalized();
            assert!(a.is_convex() && b.is_convex());
            let inter = convex_intersection(&a, &b);
            let got = inter.area();
            let reference = reference_intersection_area(&a, &b);
            assert!(
                (got - reference).abs() <= 1e-9 * (1.0 + reference),
                "case {case}: {got} vs {reference}"
            );
            // Result is convex, CCW and inside both.
            if got > 1e-9 {
                nonempty += 1;
                assert!(inter.signed_area() > 0.0);
                for &v in &inter.vertices {
                    assert!(inside_convex(&a.vertices, v, 1e-9));
                    assert!(inside_convex(&b.vertices, v, 1e-9));
                }
            }
        }
        assert!(nonempty > 200, "only {nonempty} overlapping cases");
    }

    #[test]
    fn random_convex_against_grid_estimate() {
        let mut rng = Rng::new(42);
        let mut checked = 0;
        while checked < 8 {
            let a = random_convex(&mut rng, 7).normalized();
            let b = random_convex(&mut rng, 9).normalized();
            let got = convex_intersection(&a, &b).area();
            if got < 0.1 * a.area() {
                continue;
            }
            let est = grid_intersection_area(&a, &b, 1500);
            assert!((got - est).abs() <= 1e-3 * got, "exact {got} vs grid {est}");
            checked += 1;
        }
    }

    #[test]
    fn hull_known_and_deterministic() {
        let pts = [
            [0.0, 0.0],
            [2.0, 0.0],
            [1.0, 0.0], // collinear on the bottom edge
            [2.0, 2.0],
            [0.0, 2.0],
            [1.0, 1.0], // interior
            [0.0, 0.0], // duplicate
            [f64::NAN, 1.0],
        ];
        let h = Polygon::convex_hull(&pts);
        assert_eq!(
            h.vertices,
            vec![[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]
        );
        assert_eq!(h.area(), 4.0);
        let mut rev = pts;
        rev.reverse();
        assert_eq!(Polygon::convex_hull(&rev), h);
        // Collinear input.
        let line = Polygon::convex_hull(&[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]);
        assert_eq!(line.vertices, vec![[0.0, 0.0], [2.0, 2.0]]);
        assert_eq!(line.area(), 0.0);
        assert!(Polygon::convex_hull(&[]).is_empty());
        assert_eq!(Polygon::convex_hull(&[[1.0, 2.0]]).len(), 1);
    }

    #[test]
    fn area_centroid_contains() {
        let r = Polygon::axis_aligned_rect([1.0, 2.0], [4.0, 4.0]);
        assert_eq!(r.signed_area(), 6.0);
        assert_eq!(r.centroid(), Some([2.5, 3.0]));
        assert_eq!(r.perimeter(), 10.0);
        let mut cw = r.clone();
        cw.vertices.reverse();
        assert_eq!(cw.signed_area(), -6.0);
        assert_eq!(cw.area(), 6.0);
        assert_eq!(cw.normalized().signed_area(), 6.0);
        // Triangle centroid = vertex mean; far from the origin.
        let t = Polygon::new(vec![[5e6, 3e5], [5e6 + 3.0, 3e5], [5e6, 3e5 + 6.0]]);
        let c = t.centroid().unwrap();
        assert!((c[0] - (5e6 + 1.0)).abs() < 1e-9 && (c[1] - (3e5 + 2.0)).abs() < 1e-9);
        assert_eq!(t.area(), 9.0);
        assert_eq!(t.vertex_mean(), Some([5e6 + 1.0, 3e5 + 2.0]));
        assert_eq!(Polygon::new(vec![[0.0, 0.0], [1.0, 1.0]]).centroid(), None);
        // contains_point on an L shape (non-convex), boundary inclusive.
        let l = Polygon::new(vec![
            [0.0, 0.0],
            [2.0, 0.0],
            [2.0, 1.0],
            [1.0, 1.0],
            [1.0, 2.0],
            [0.0, 2.0],
        ]);
        assert!(!l.is_convex());
        assert_eq!(l.area(), 3.0);
        assert!(l.contains_point([0.5, 1.5]));
        assert!(l.contains_point([1.5, 0.5]));
        assert!(!l.contains_point([1.5, 1.5]));
        assert!(l.contains_point([1.0, 1.5])); // on an edge
        assert!(l.contains_point([2.0, 0.0])); // a vertex
        assert!(!l.contains_point([-0.1, 0.5]));
        assert!(!Polygon::empty().contains_point([0.0, 0.0]));
        // Star (winds twice) is not convex.
        let star: Vec<[f64; 2]> = (0..5)
            .map(|k| {
                let a = (k * 2) as f64 * std::f64::consts::TAU / 5.0;
                [a.cos(), a.sin()]
            })
            .collect();
        assert!(!Polygon::new(star).is_convex());
        assert!(r.is_convex());
    }

    #[test]
    fn half_plane_clip() {
        let r = Polygon::axis_aligned_rect([0.0, 0.0], [2.0, 2.0]);
        // Keep x + y <= 1: the lower-left triangle.
        let c = r.clip_half_plane([1.0, 1.0], 1.0);
        assert_eq!(c.area(), 0.5);
        assert!(r.clip_half_plane([1.0, 0.0], -1.0).is_empty());
        assert_eq!(r.clip_half_plane([1.0, 0.0], 5.0), r);
        // Clip through a vertex does not duplicate it.
        let d = r.clip_half_plane([1.0, -1.0], 0.0);
        assert_eq!(d.len(), 3);
        assert_eq!(d.area(), 2.0);
    }

    fn cfg() -> ProptestConfig {
        ProptestConfig {
            cases: 1000,
            rng_seed: RngSeed::Fixed(0x9017),
            failure_persistence: None,
            ..ProptestConfig::default()
        }
    }

    proptest! {
        #![proptest_config(cfg())]

        #[test]
        fn iou_properties(seed in any::<u64>(), na in 3usize..12, nb in 3usize..12, scale in 1e-2f64..1e4, shift in -1e4f64..1e4) {
            let mut rng = Rng::new(seed);
            let f = |p: [f64; 2]| [p[0] * scale + shift, p[1] * scale - shift];
            let a = random_convex(&mut rng, na).map(f);
            let b = random_convex(&mut rng, nb).map(f);
            let i_ab = iou(&a, &b);
            let i_ba = iou(&b, &a);
            prop_assert!((0.0..=1.0).contains(&i_ab));
            prop_assert!((i_ab - i_ba).abs() < 1e-9);
            prop_assert!((iou(&a, &a) - 1.0).abs() < 1e-9);
            let inter = convex_intersection(&a, &b).area();
            prop_assert!(inter <= a.area().min(b.area()) * (1.0 + 1e-9));
            let reference = reference_intersection_area(&a.normalized(), &b.normalized());
            prop_assert!((inter - reference).abs() <= 1e-8 * (reference + a.area().min(b.area()) * 1e-6));
            // The hull of a convex polygon's vertices is itself.
            let h = Polygon::convex_hull(&a.vertices);
            prop_assert!((h.area() - a.area()).abs() <= 1e-9 * a.area());
        }
    }
}

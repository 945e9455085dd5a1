//! Perspective RGB, depth and land-cover labels of a textured height field,
//! with occlusion, plus the visible-surface point cloud of a rendered frame.
//!
//! # Method
//!
//! [`render`] works in four steps:
//!
//! 1. **Checks**: the camera must be above the ground under it
//!    ([`Scene::height_at`]) and inside the scene extent, else
//!    [`Error::Frame`].
//! 2. **Ground window**: the part of the map the view can see is the
//!    frustum (cut at `near` and `far`, both depths along the optical axis)
//!    intersected with the slab between the scene's lowest and highest
//!    elevation. Its horizontal bounding box (exact: the 12 frustum edges are
//!    clipped to the slab) clipped to the extent is fetched with
//!    [`Scene::window`] at the window GSD (see [`RenderParams::window_gsd`]).
//! 3. **Visibility**: the window's cell centres are the vertices of a
//!    triangle mesh (each quad of four neighbouring centres split along the
//!    diagonal from its north-west to its south-east vertex). Every triangle
//!    is rasterised at the pixel centres into a z-buffer of 64-bit keys
//!    `(depth as f32 bits) << 32 | triangle id`, updated with an atomic
//!    `fetch_min`. A minimum does not depend on the order of the updates, so
//!    the result is the same for any number of threads; ties between equal
//!    depths go to the lower triangle id. Shared edges are evaluated with one
//!    canonical vertex order and the inside test includes the edge, so there
//!    are no cracks between triangles. Triangles with a vertex closer than
//!    `near` or with a NaN elevation are skipped.
//! 4. **Shading**: each pixel intersects its centre ray with the plane of the
//!    triangle that won the z-buffer (exact, hence perspective-correct);
//!    depth is that point's z in the camera frame, the colour is the bilinear
//!    sample of the window's RGB at the point's map `(x, y)`, the label the
//!    nearest window cell's.
//!
//! Pixels that see nothing get the background colour, NaN depth and label
//! `Unknown`; they are counted by reason (outside the map, NaN elevation,
//! sky or ground beyond `far`). When fewer than
//! [`RenderParams::min_coverage`] of the pixels see the map, [`render`]
//! fails with [`Error::Frame`] listing those counts, never returning a
//! silently empty image.
//!
//! Walls (the steep triangles between a roof and the ground) get the colour
//! of the texture at their map position, i.e. smeared roof/ground colours.
//!
//! # Determinism
//!
//! Work is split in fixed chunks (bands of window rows, rows of the image);
//! every pixel depends only on the inputs, so the output bytes are identical
//! for any `RAYON_NUM_THREADS`. Noise in [`visible_cloud`] is keyed by
//! `(seed, pixel index)`.

use crate::scene::{LandCover, Scene, SceneInfo, SceneWindow};
use crate::{Error, Result};
use rayon::prelude::*;
use skyloc_core::camera::Intrinsics;
use skyloc_core::pointcloud::PointCloud;
use skyloc_core::pose::Pose;
use skyloc_core::raster::Raster;
use std::sync::atomic::{AtomicU64, Ordering};

pub(crate) mod rng;
#[cfg(test)]
pub(crate) mod test_scenes;

use rng::SplitMix64;

/// Default near plane, metres (depth along the optical axis).
pub const DEFAULT_NEAR_M: f64 = 0.5;
/// Default far plane, metres (depth along the optical axis).
pub const DEFAULT_FAR_M: f64 = 5000.0;
/// Default minimum fraction of pixels that must see the map.
pub const DEFAULT_MIN_COVERAGE: f64 = 0.98;
/// Default limit on the cells of the fetched window (about 2048 x 2048).
pub const DEFAULT_MAX_WINDOW_PIXELS: usize = 1 << 22;
/// The automatic window GSD is this fraction of the image's ground sample
/// distance at the nearest visible ground (depth / focal length).
pub const AUTO_GSD_FRACTION: f64 = 1.0;
/// The automatic window GSD is never finer than the scene's native GSD
/// times this factor.
pub const AUTO_GSD_FLOOR_FACTOR: f64 = 0.25;
/// The automatic window GSD is never coarser than the scene's native GSD
/// times this factor (unless the window would exceed
/// [`RenderParams::max_window_pixels`], which wins).
pub const AUTO_GSD_CEIL_FACTOR: f64 = 4.0;
/// Growth factor of the GSD while searching for a window that fits the
/// pixel limit.
const GSD_GROWTH: f64 = 1.05;
/// Window rows (triangle-mesh quad rows) per parallel task.
const BAND_ROWS: usize = 16;
/// The z-buffer value of a pixel that no triangle covers.
const NO_HIT: u64 = u64::MAX;
/// Below this |cos| between a pixel ray and a triangle's normal the
/// z-buffer depth is used instead of the ray-plane intersection.
const GRAZING_COS: f64 = 1e-9;

/// Parameters of [`render`].
#[derive(Debug, Clone, PartialEq)]
pub struct RenderParams {
    /// Near plane: depth along the optical axis, metres, `> 0`.
    pub near: f64,
    /// Far plane: depth along the optical axis, metres, `> near`. Ground
    /// beyond it is not drawn (counts as "beyond far").
    pub far: f64,
    /// Window GSD, metres per cell. `None`: automatic, i.e.
    /// [`AUTO_GSD_FRACTION`] of the image GSD (depth / focal length) at the
    /// nearest visible ground (the nearest point of the view at or below
    /// the ground height under the camera, within the scene's height range),
    /// clamped to `[native * AUTO_GSD_FLOOR_FACTOR, native *
    /// AUTO_GSD_CEIL_FACTOR]`, then coarsened (by 5 % steps) until the
    /// window fits `max_window_pixels`. An explicit GSD whose window exceeds
    /// the limit is an error.
    pub window_gsd: Option<f64>,
    /// Fraction of pixels that must see the map, in `[0, 1]`.
    pub min_coverage: f64,
    /// Most cells of the fetched window (memory and time bound).
    pub max_window_pixels: usize,
    /// RGB of pixels that see nothing.
    pub background: [u8; 3],
}

impl Default for RenderParams {
    fn default() -> Self {
        Self {
            near: DEFAULT_NEAR_M,
            far: DEFAULT_FAR_M,
            window_gsd: None,
            min_coverage: DEFAULT_MIN_COVERAGE,
            max_window_pixels: DEFAULT_MAX_WINDOW_PIXELS,
            background: [0, 0, 0],
        }
    }
}

impl RenderParams {
    /// Checks every field's domain.
    pub fn validate(&self) -> Result<()> {
        if !(self.near.is_finite() && self.near > 0.0) {
            return Err(Error::params(format!(
                "render near plane {} must be positive",
                self.near
            )));
        }
        if !(self.far.is_finite() && self.far > self.near) {
            return Err(Error::params(format!(
                "render far plane {} must be finite and beyond near {}",
                self.far, self.near
            )));
        }
        if let Some(g) = self.window_gsd
            && !(g.is_finite() && g > 0.0)
        {
            return Err(Error::params(format!(
                "render window gsd {g} must be positive"
            )));
        }
        if !(0.0..=1.0).contains(&self.min_coverage) {
            return Err(Error::params(format!(
                "render min_coverage {} must be in [0, 1]",
                self.min_coverage
            )));
        }
        if self.max_window_pixels < 4 {
            return Err(Error::params(format!(
                "render max_window_pixels {} must be at least 4",
                self.max_window_pixels
            )));
        }
        Ok(())
    }
}

/// One rendered frame.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderOutput {
    /// Colour, 3 bands (RGB), no georeference.
    pub rgb: Raster<u8>,
    /// Depth: z along the optical axis, metres; NaN where no ground is seen.
    pub depth: Raster<f32>,
    /// Land-cover class per pixel ([`LandCover`] values; `Unknown` where no
    /// ground is seen or the scene has no labels).
    pub labels: Raster<u8>,
    /// Fraction of pixels that see the map.
    pub coverage: f64,
    /// The GSD of the fetched window, metres.
    pub window_gsd: f64,
    /// South-west corner of the fetched window (map frame).
    pub window_min: [f64; 2],
    /// North-east corner of the fetched window (map frame).
    pub window_max: [f64; 2],
}

/// An [`Error::Frame`] naming the camera position.
fn frame_error(center: [f64; 3], reason: impl Into<String>) -> Error {
    Error::Frame {
        frame: format!(
            "camera at ({:.2}, {:.2}, {:.2})",
            center[0], center[1], center[2]
        ),
        reason: reason.into(),
    }
}

/// Camera geometry in plain `f64`: centre, rotation, and the world ray of a
/// pixel scaled so that its camera z is 1 (so the ray parameter is depth).
#[derive(Debug, Clone, Copy)]
struct Camera {
    c: [f64; 3],
    r: [[f64; 3]; 3],
    t: [f64; 3],
    k: Intrinsics,
}

impl Camera {
    fn new(pose: &Pose, k: &Intrinsics) -> Self {
        Self {
            c: pose.camera_center(),
            r: pose.rotation_matrix(),
            t: pose.translation,
            k: *k,
        }
    }

    /// World direction whose camera z is 1, through image point `(u, v)`.
    fn ray(&self, u: f64, v: f64) -> [f64; 3] {
        let x = (u - self.k.cx) / self.k.fx;
        let y = (v - self.k.cy) / self.k.fy;
        let r = &self.r;
        // Rᵀ (x, y, 1).
        [
            r[0][0] * x + r[1][0] * y + r[2][0],
            r[0][1] * x + r[1][1] * y + r[2][1],
            r[0][2] * x + r[1][2] * y + r[2][2],
        ]
    }

    /// World point to camera frame.
    fn world_to_camera(&self, p: [f64; 3]) -> [f64; 3] {
        let r = &self.r;
        [
            r[0][0] * p[0] + r[0][1] * p[1] + r[0][2] * p[2] + self.t[0],
            r[1][0] * p[0] + r[1][1] * p[1] + r[1][2] * p[2] + self.t[1],
            r[2][0] * p[0] + r[2][1] * p[1] + r[2][2] * p[2] + self.t[2],
        ]
    }

    fn at(&self, d: [f64; 3], s: f64) -> [f64; 3] {
        [
            self.c[0] + s * d[0],
            self.c[1] + s * d[1],
            self.c[2] + s * d[2],
        ]
    }
}

/// The ground the view can see: horizontal bounding box and the smallest
/// depth of the visible part of the height slab.
#[derive(Debug, Clone, Copy)]
struct ViewWindow {
    min: [f64; 2],
    max: [f64; 2],
    nearest_depth: f64,
}

/// Camera-below-ground / outside-map checks.
fn check_camera(info: &SceneInfo, scene: &dyn Scene, c: [f64; 3]) -> Result<()> {
    if !c.iter().all(|v| v.is_finite()) {
        return Err(frame_error(c, "camera centre is not finite"));
    }
    if !info.contains(c[0], c[1]) {
        return Err(frame_error(
            c,
            format!(
                "camera outside the map (extent {:?}..{:?})",
                info.min, info.max
            ),
        ));
    }
    if let Some(g) = scene.height_at(c[0], c[1])
        && g >= c[2]
    {
        return Err(frame_error(
            c,
            format!("camera below ground (ground at {g:.2} m)"),
        ));
    }
    Ok(())
}

/// Exact bounding box of frustum ∩ height slab, clipped to the extent.
/// Frustum edges `((point, depth), (point, depth))` clipped to the slab
/// `lo <= z <= hi`: horizontal bounding box and smallest depth of the
/// clipped parts (infinite when nothing is left).
fn clip_to_slab(edges: &[Edge], lo: f64, hi: f64) -> ([f64; 2], [f64; 2], f64) {
    let mut min = [f64::INFINITY; 2];
    let mut max = [f64::NEG_INFINITY; 2];
    let mut nearest = f64::INFINITY;
    for &((a, da), (b, db)) in edges {
        // Clip a + s (b - a), s in [0, 1], to lo <= z <= hi.
        let (mut s0, mut s1) = (0.0_f64, 1.0_f64);
        let dz = b[2] - a[2];
        if dz.abs() < f64::MIN_POSITIVE {
            if a[2] < lo || a[2] > hi {
                continue;
            }
        } else {
            let (ta, tb) = ((lo - a[2]) / dz, (hi - a[2]) / dz);
            s0 = s0.max(ta.min(tb));
            s1 = s1.min(ta.max(tb));
            if s0 > s1 {
                continue;
            }
        }
        for s in [s0, s1] {
            let p = [a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])];
            min = [min[0].min(p[0]), min[1].min(p[1])];
            max = [max[0].max(p[0]), max[1].max(p[1])];
            nearest = nearest.min(da + s * (db - da));
        }
    }
    (min, max, nearest)
}

/// A frustum edge: two (world point, depth) ends.
type Edge = (([f64; 3], f64), ([f64; 3], f64));

fn view_window(
    info: &SceneInfo,
    cam: &Camera,
    near: f64,
    far: f64,
    ground_under: Option<f64>,
) -> Result<ViewWindow> {
    let (zmin, zmax) = info.height_range;
    if !(zmin.is_finite() && zmax.is_finite() && zmax >= zmin) {
        return Err(Error::Scene(format!(
            "scene {}: invalid height range {:?}",
            info.name, info.height_range
        )));
    }
    let (w, h) = (f64::from(cam.k.width), f64::from(cam.k.height));
    let corners = [[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]];
    // (world point, depth) of the frustum's 8 vertices.
    let vert = |i: usize, depth: f64| {
        let [u, v] = corners[i % 4];
        (cam.at(cam.ray(u, v), depth), depth)
    };
    let mut edges = Vec::with_capacity(12);
    for i in 0..4 {
        edges.push((vert(i, near), vert(i, far)));
        edges.push((vert(i, near), vert(i + 1, near)));
        edges.push((vert(i, far), vert(i + 1, far)));
    }
    let (min, max, nearest_slab) = clip_to_slab(&edges, zmin, zmax);
    // The "nearest ground" for the automatic GSD: the nearest visible point
    // at or below the ground under the camera (roofs above it are sampled
    // somewhat finer than the image, not coarser).
    let zref = ground_under.map_or(zmax, |g| g.clamp(zmin, zmax));
    let (_, _, nearest_ground) = clip_to_slab(&edges, zmin, zref);
    let nearest = if nearest_ground.is_finite() {
        nearest_ground
    } else {
        nearest_slab
    };
    if !(nearest.is_finite() && min[0].is_finite() && max[0].is_finite()) {
        return Err(frame_error(
            cam.c,
            format!(
                "the view does not reach the ground (heights {zmin:.1}..{zmax:.1} m) within far = {far} m"
            ),
        ));
    }
    let min = [min[0].max(info.min[0]), min[1].max(info.min[1])];
    let max = [max[0].min(info.max[0]), max[1].min(info.max[1])];
    if !(max[0] > min[0] && max[1] > min[1]) {
        return Err(frame_error(
            cam.c,
            "the camera looks outside the map (its view misses the extent)",
        ));
    }
    Ok(ViewWindow {
        min,
        max,
        nearest_depth: nearest,
    })
}

/// The window GSD and snapped grid for a view.
fn choose_gsd(
    info: &SceneInfo,
    view: &ViewWindow,
    k: &Intrinsics,
    params: &RenderParams,
) -> Result<f64> {
    if let Some(g) = params.window_gsd {
        SceneWindow::grid(view.min, view.max, g, params.max_window_pixels)?;
        return Ok(g);
    }
    let native = info.gsd;
    if !(native.is_finite() && native > 0.0) {
        return Err(Error::Scene(format!(
            "scene {}: native gsd {native} must be positive",
            info.name
        )));
    }
    let image_gsd = view.nearest_depth.max(params.near) / k.fx.max(k.fy);
    let mut g = (AUTO_GSD_FRACTION * image_gsd)
        .max(native * AUTO_GSD_FLOOR_FACTOR)
        .min(native * AUTO_GSD_CEIL_FACTOR);
    let area = (view.max[0] - view.min[0]) * (view.max[1] - view.min[1]);
    g = g.max((area / params.max_window_pixels as f64).sqrt());
    // Snapping can add a row and a column: grow until the grid fits.
    for _ in 0..200 {
        if SceneWindow::grid(view.min, view.max, g, params.max_window_pixels).is_ok() {
            return Ok(g);
        }
        g *= GSD_GROWTH;
    }
    Err(Error::params(format!(
        "no window gsd fits {} px for the view {:?}..{:?}",
        params.max_window_pixels, view.min, view.max
    )))
}

/// Renders RGB, depth and labels of `scene` seen by the camera `pose`, `k`
/// (see the [module docs](self) for the method).
///
/// Errors: [`Error::InvalidParams`] for bad parameters or intrinsics,
/// [`Error::Frame`] when the camera is below ground or outside the map, the
/// view misses the map, or fewer than `min_coverage` of the pixels see the
/// map (the message says how many look outside the map, see NaN elevation
/// or see sky / ground beyond `far`); scene errors pass through.
pub fn render(
    scene: &dyn Scene,
    pose: &Pose,
    k: &Intrinsics,
    params: &RenderParams,
) -> Result<RenderOutput> {
    params.validate()?;
    k.validate()?;
    let info = scene.info();
    let cam = Camera::new(pose, k);
    check_camera(info, scene, cam.c)?;
    let ground_under = scene.height_at(cam.c[0], cam.c[1]);
    let view = view_window(info, &cam, params.near, params.far, ground_under)?;
    let gsd = choose_gsd(info, &view, k, params)?;
    // One cell of margin so that bilinear lookups at the border have data.
    let min = [view.min[0] - gsd, view.min[1] - gsd];
    let max = [view.max[0] + gsd, view.max[1] + gsd];
    let window = scene.window(min, max, gsd)?;
    check_window(&window)?;
    let zbuf = rasterise(&window, &cam, params)?;
    let out = shade(&window, &cam, info, params, &zbuf)?;
    let n = zbuf.len() as f64;
    let coverage = out.hits as f64 / n;
    if coverage < params.min_coverage {
        return Err(frame_error(
            cam.c,
            format!(
                "only {:.1} % of the pixels see the map (minimum {:.1} %): {} px look outside the map, {} px see NaN elevation, {} px see sky or ground beyond far = {} m",
                100.0 * coverage,
                100.0 * params.min_coverage,
                out.outside,
                out.no_data,
                out.sky,
                params.far
            ),
        ));
    }
    let (w, h) = (k.width as usize, k.height as usize);
    Ok(RenderOutput {
        rgb: Raster::new(w, h, 3, out.rgb)?,
        depth: Raster::new(w, h, 1, out.depth)?,
        labels: Raster::new(w, h, 1, out.labels)?,
        coverage,
        window_gsd: gsd,
        window_min: [
            window.origin[0],
            window.origin[1] - window.height as f64 * gsd,
        ],
        window_max: [
            window.origin[0] + window.width as f64 * gsd,
            window.origin[1],
        ],
    })
}

/// Checks a scene window's sizes (scenes are external code).
fn check_window(w: &SceneWindow) -> Result<()> {
    let n = w.width.saturating_mul(w.height);
    let labels_ok = w.labels.as_ref().is_none_or(|l| l.len() == n);
    if w.rgb.len() != n || w.elevation.len() != n || !labels_ok {
        return Err(Error::Scene(format!(
            "scene window of {} x {} has {} colours, {} elevations",
            w.width,
            w.height,
            w.rgb.len(),
            w.elevation.len()
        )));
    }
    if w.width < 2 || w.height < 2 {
        return Err(Error::Scene(format!(
            "scene window of {} x {} cells is too small to render",
            w.width, w.height
        )));
    }
    // Triangle ids must fit in 32 bits below the NO_HIT sentinel.
    if (w.width - 1) as u64 * (w.height - 1) as u64 * 2 >= u64::from(u32::MAX) {
        return Err(Error::params(format!(
            "scene window of {} x {} cells has too many triangles",
            w.width, w.height
        )));
    }
    Ok(())
}

/// A projected mesh vertex: pixel coordinates and depth; `z` NaN when the
/// vertex is unusable (NaN elevation or closer than `near`).
#[derive(Debug, Clone, Copy)]
struct Vert {
    u: f64,
    v: f64,
    z: f64,
}

/// Edge function of `p` against the directed edge `a -> b`, computed in
/// the canonical order of the vertex ids so that both triangles sharing an
/// edge get bit-identical values (of opposite sign).
#[inline]
fn edge(a: &Vert, ia: usize, b: &Vert, ib: usize, pu: f64, pv: f64) -> f64 {
    if ia < ib {
        (b.u - a.u) * (pv - a.v) - (b.v - a.v) * (pu - a.u)
    } else {
        -((a.u - b.u) * (pv - b.v) - (a.v - b.v) * (pu - b.u))
    }
}

/// The z-buffer of `(depth bits << 32 | triangle id)` keys, row-major.
fn rasterise(win: &SceneWindow, cam: &Camera, params: &RenderParams) -> Result<Vec<u64>> {
    let (iw, ih) = (cam.k.width as usize, cam.k.height as usize);
    let npx = iw
        .checked_mul(ih)
        .ok_or_else(|| Error::params("image size overflows"))?;
    let zbuf: Vec<AtomicU64> = (0..npx).map(|_| AtomicU64::new(NO_HIT)).collect();
    let (ww, wh) = (win.width, win.height);
    let quads_per_row = ww - 1;
    let bands = (wh - 1).div_ceil(BAND_ROWS);
    let (near, far) = (params.near, params.far);
    let (fw, fh) = (iw as f64, ih as f64);
    (0..bands).into_par_iter().for_each(|band| {
        let r0 = band * BAND_ROWS;
        let r1 = ((band + 1) * BAND_ROWS).min(wh - 1); // quad rows r0..r1
        // Project vertex rows r0..=r1.
        let mut verts = Vec::with_capacity((r1 - r0 + 1) * ww);
        for r in r0..=r1 {
            let y = win.origin[1] - (r as f64 + 0.5) * win.gsd;
            for c in 0..ww {
                let x = win.origin[0] + (c as f64 + 0.5) * win.gsd;
                let z = win.elevation.get(r * ww + c).copied().unwrap_or(f32::NAN);
                let p = cam.world_to_camera([x, y, f64::from(z)]);
                let ok = z.is_finite() && p[2] >= near;
                verts.push(if ok {
                    let iz = 1.0 / p[2];
                    Vert {
                        u: cam.k.fx * p[0] * iz + cam.k.cx,
                        v: cam.k.fy * p[1] * iz + cam.k.cy,
                        z: p[2],
                    }
                } else {
                    Vert {
                        u: 0.0,
                        v: 0.0,
                        z: f64::NAN,
                    }
                });
            }
        }
        for r in r0..r1 {
            let lr = r - r0;
            for c in 0..quads_per_row {
                let i00 = lr * ww + c;
                let (i10, i01, i11) = (i00 + 1, i00 + ww, i00 + ww + 1);
                let (Some(v00), Some(v10), Some(v01), Some(v11)) = (
                    verts.get(i00),
                    verts.get(i10),
                    verts.get(i01),
                    verts.get(i11),
                ) else {
                    continue;
                };
                if !quad_may_cover_a_pixel([v00, v10, v01, v11], fw, fh) {
                    continue;
                }
                let q = (r * quads_per_row + c) as u64;
                // Global vertex ids fix the canonical edge order.
                let g00 = r * ww + c;
                let (g10, g01, g11) = (g00 + 1, g00 + ww, g00 + ww + 1);
                // NW-NE-SE and NW-SE-SW.
                let tris = [
                    ([(v00, g00), (v10, g10), (v11, g11)], 2 * q),
                    ([(v00, g00), (v11, g11), (v01, g01)], 2 * q + 1),
                ];
                for (t, id) in tris {
                    raster_triangle(&t, id, &zbuf, iw, fw, fh, near, far);
                }
            }
        }
    });
    Ok(zbuf.into_iter().map(AtomicU64::into_inner).collect())
}

/// Whether the pixel-space bounding box of a quad's (finite) vertices
/// contains a pixel centre; most quads of a window finer than the image do
/// not, and are skipped before any triangle setup.
#[inline]
fn quad_may_cover_a_pixel(v: [&Vert; 4], fw: f64, fh: f64) -> bool {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in v {
        if !p.z.is_finite() {
            // One triangle may still be whole: decide per triangle.
            return true;
        }
        lo = [lo[0].min(p.u), lo[1].min(p.v)];
        hi = [hi[0].max(p.u), hi[1].max(p.v)];
    }
    let (c0, c1) = centre_range(lo[0], hi[0], fw);
    let (r0, r1) = centre_range(lo[1], hi[1], fh);
    c0 <= c1 && r0 <= r1
}

/// Floor without a libm call (x86-64 baseline has no SSE4.1 `roundsd`);
/// saturates far outside the `i64` range, which callers clamp anyway.
#[inline]
fn fast_floor(x: f64) -> i64 {
    let t = x as i64;
    if (t as f64) > x { t - 1 } else { t }
}

/// Indices `i` of the pixel centres `i + 0.5` inside `[lo, hi]`, clamped to
/// `[0, size - 1]` (empty when the first exceeds the second).
#[inline]
fn centre_range(lo: f64, hi: f64, size: f64) -> (i64, i64) {
    let lo = lo.max(-1.0);
    let hi = hi.min(size + 1.0);
    // ceil(lo - 0.5) = -floor(0.5 - lo).
    let first = (-fast_floor(0.5 - lo)).max(0);
    let last = fast_floor(hi - 0.5).min(size as i64 - 1);
    (first, last)
}

/// Rasterises one triangle at the pixel centres into the z-buffer.
#[allow(clippy::too_many_arguments)]
#[inline]
fn raster_triangle(
    t: &[(&Vert, usize); 3],
    id: u64,
    zbuf: &[AtomicU64],
    iw: usize,
    fw: f64,
    fh: f64,
    near: f64,
    far: f64,
) {
    let [(a, ia), (b, ib), (c, ic)] = *t;
    if !(a.z.is_finite() && b.z.is_finite() && c.z.is_finite()) {
        return;
    }
    let umin = a.u.min(b.u).min(c.u);
    let umax = a.u.max(b.u).max(c.u);
    let vmin = a.v.min(b.v).min(c.v);
    let vmax = a.v.max(b.v).max(c.v);
    // Pixel centres (px + 0.5) inside [umin, umax].
    let (cmin, cmax) = centre_range(umin, umax, fw);
    let (rmin, rmax) = centre_range(vmin, vmax, fh);
    if !(cmin <= cmax && rmin <= rmax) {
        return;
    }
    let area = edge(a, ia, b, ib, c.u, c.v);
    if area == 0.0 || !area.is_finite() {
        return;
    }
    let inv_area = 1.0 / area;
    let (iza, izb, izc) = (1.0 / a.z, 1.0 / b.z, 1.0 / c.z);
    let (c0, c1, r0, r1) = (cmin as usize, cmax as usize, rmin as usize, rmax as usize);
    for py in r0..=r1 {
        let pv = py as f64 + 0.5;
        for px in c0..=c1 {
            let pu = px as f64 + 0.5;
            // Barycentric weights (normalised by the signed area, so inside
            // means all >= 0 for either orientation).
            let wa = edge(b, ib, c, ic, pu, pv) * inv_area;
            let wb = edge(c, ic, a, ia, pu, pv) * inv_area;
            let wc = edge(a, ia, b, ib, pu, pv) * inv_area;
            if wa < 0.0 || wb < 0.0 || wc < 0.0 {
                continue;
            }
            let z = 1.0 / (wa * iza + wb * izb + wc * izc);
            if !(z >= near && z <= far) {
                continue;
            }
            let key = (u64::from((z as f32).to_bits()) << 32) | id;
            if let Some(cell) = zbuf.get(py * iw + px)
                && key < cell.load(Ordering::Relaxed)
            {
                cell.fetch_min(key, Ordering::Relaxed);
            }
        }
    }
}

/// Shaded buffers and the no-hit counts by reason.
struct Shaded {
    rgb: Vec<u8>,
    depth: Vec<f32>,
    labels: Vec<u8>,
    hits: usize,
    outside: usize,
    no_data: usize,
    sky: usize,
}

/// Per-row counts: hits, outside, no data, sky.
type Counts = [usize; 4];

fn shade(
    win: &SceneWindow,
    cam: &Camera,
    info: &SceneInfo,
    params: &RenderParams,
    zbuf: &[u64],
) -> Result<Shaded> {
    let (iw, ih) = (cam.k.width as usize, cam.k.height as usize);
    let mut rgb = vec![0u8; iw * ih * 3];
    let mut depth = vec![f32::NAN; iw * ih];
    let mut labels = vec![0u8; iw * ih];
    let low_z = info.height_range.0;
    let counts: Vec<Counts> = rgb
        .par_chunks_mut(iw * 3)
        .zip(depth.par_chunks_mut(iw))
        .zip(labels.par_chunks_mut(iw))
        .enumerate()
        .map(|(py, ((rgb_row, depth_row), label_row))| {
            let mut counts = [0usize; 4];
            let pv = py as f64 + 0.5;
            for px in 0..iw {
                let pu = px as f64 + 0.5;
                let d = cam.ray(pu, pv);
                let key = zbuf.get(py * iw + px).copied().unwrap_or(NO_HIT);
                let out_rgb = rgb_row.get_mut(px * 3..px * 3 + 3);
                let Some(out_rgb) = out_rgb else { continue };
                if key == NO_HIT {
                    out_rgb.copy_from_slice(&params.background);
                    counts[miss_reason(cam, d, info, low_z, params.far)] += 1;
                    continue;
                }
                let zkey = f64::from(f32::from_bits((key >> 32) as u32));
                let s = triangle_depth(win, cam, d, (key & u64::from(u32::MAX)) as usize)
                    .unwrap_or(zkey);
                let p = cam.at(d, s);
                out_rgb.copy_from_slice(&sample_rgb(win, p[0], p[1]));
                if let Some(v) = depth_row.get_mut(px) {
                    *v = s as f32;
                }
                if let Some(v) = label_row.get_mut(px) {
                    *v = sample_label(win, p[0], p[1]);
                }
                counts[0] += 1;
            }
            counts
        })
        .collect();
    let mut total = [0usize; 4];
    for c in counts {
        for (t, v) in total.iter_mut().zip(c) {
            *t += v;
        }
    }
    Ok(Shaded {
        rgb,
        depth,
        labels,
        hits: total[0],
        outside: total[1],
        no_data: total[2],
        sky: total[3],
    })
}

/// Why a pixel ray sees nothing: 1 outside the map, 2 NaN elevation, 3 sky
/// or ground beyond `far`, judged where the ray meets the plane of the
/// scene's lowest elevation.
fn miss_reason(cam: &Camera, d: [f64; 3], info: &SceneInfo, low_z: f64, far: f64) -> usize {
    if d[2] >= 0.0 {
        return 3;
    }
    let s = (low_z - cam.c[2]) / d[2];
    if !(s.is_finite() && s > 0.0) || s > far {
        return 3;
    }
    let p = cam.at(d, s);
    if info.contains(p[0], p[1]) { 2 } else { 1 }
}

/// World vertex `(col, row)` of the window mesh.
fn mesh_vertex(win: &SceneWindow, c: usize, r: usize) -> Option<[f64; 3]> {
    let z = win.elevation.get(r * win.width + c)?;
    let [x, y] = win.pixel_center(c, r);
    Some([x, y, f64::from(*z)])
}

/// Depth at which the ray `d` (camera z = 1 per unit) meets the plane of
/// triangle `id`; `None` at grazing incidence.
fn triangle_depth(win: &SceneWindow, cam: &Camera, d: [f64; 3], id: usize) -> Option<f64> {
    let q = id / 2;
    let qw = win.width - 1;
    let (c, r) = (q % qw, q / qw);
    let a = mesh_vertex(win, c, r)?;
    let (b, e) = if id.is_multiple_of(2) {
        (mesh_vertex(win, c + 1, r)?, mesh_vertex(win, c + 1, r + 1)?)
    } else {
        (mesh_vertex(win, c + 1, r + 1)?, mesh_vertex(win, c, r + 1)?)
    };
    let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let ae = [e[0] - a[0], e[1] - a[1], e[2] - a[2]];
    let n = [
        ab[1] * ae[2] - ab[2] * ae[1],
        ab[2] * ae[0] - ab[0] * ae[2],
        ab[0] * ae[1] - ab[1] * ae[0],
    ];
    let nd = n[0] * d[0] + n[1] * d[1] + n[2] * d[2];
    let nn = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    let dn = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    if nd.abs() <= GRAZING_COS * nn * dn {
        return None;
    }
    let num = n[0] * (a[0] - cam.c[0]) + n[1] * (a[1] - cam.c[1]) + n[2] * (a[2] - cam.c[2]);
    let s = num / nd;
    (s.is_finite() && s > 0.0).then_some(s)
}

/// Fractional cell coordinates of map `(x, y)` (cell centres at integers),
/// clamped to the grid.
fn cell_coords(win: &SceneWindow, x: f64, y: f64) -> (f64, f64) {
    let u = ((x - win.origin[0]) / win.gsd - 0.5).clamp(0.0, (win.width - 1) as f64);
    let v = ((win.origin[1] - y) / win.gsd - 0.5).clamp(0.0, (win.height - 1) as f64);
    (u, v)
}

/// Bilinear colour of the window at map `(x, y)`.
fn sample_rgb(win: &SceneWindow, x: f64, y: f64) -> [u8; 3] {
    let (u, v) = cell_coords(win, x, y);
    let (c, r) = (u.floor() as usize, v.floor() as usize);
    let (c1, r1) = ((c + 1).min(win.width - 1), (r + 1).min(win.height - 1));
    let (fu, fv) = (u - c as f64, v - r as f64);
    let at = |cc: usize, rr: usize| win.rgb.get(rr * win.width + cc).copied().unwrap_or([0; 3]);
    let (p00, p10, p01, p11) = (at(c, r), at(c1, r), at(c, r1), at(c1, r1));
    let mut out = [0u8; 3];
    for (i, o) in out.iter_mut().enumerate() {
        let top = f64::from(p00[i]) * (1.0 - fu) + f64::from(p10[i]) * fu;
        let bottom = f64::from(p01[i]) * (1.0 - fu) + f64::from(p11[i]) * fu;
        *o = (top * (1.0 - fv) + bottom * fv).round().clamp(0.0, 255.0) as u8;
    }
    out
}

/// Label of the window cell nearest to map `(x, y)`.
fn sample_label(win: &SceneWindow, x: f64, y: f64) -> u8 {
    let Some(labels) = &win.labels else {
        return LandCover::Unknown as u8;
    };
    let (u, v) = cell_coords(win, x, y);
    let (c, r) = (u.round() as usize, v.round() as usize);
    labels
        .get(r * win.width + c)
        .copied()
        .unwrap_or(LandCover::Unknown as u8)
}

/// World points of the pixel centres of a depth map: `C + depth · Rᵀ
/// ((u - cx)/fx, (v - cy)/fy, 1)`, row-major, `[NaN; 3]` where the depth is
/// NaN. The loop runs over the depth raster's own size (band 0).
pub fn depth_to_world(depth: &Raster<f32>, pose: &Pose, k: &Intrinsics) -> Vec<[f64; 3]> {
    let cam = Camera::new(pose, k);
    let mut out = Vec::with_capacity(depth.width * depth.height);
    for r in 0..depth.height {
        for c in 0..depth.width {
            let z = depth.get(c, r, 0).map_or(f64::NAN, f64::from);
            out.push(if z.is_finite() {
                cam.at(cam.ray(c as f64 + 0.5, r as f64 + 0.5), z)
            } else {
                [f64::NAN; 3]
            });
        }
    }
    out
}

/// The frame of the points of [`visible_cloud`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CloudFrame {
    /// Map frame (x east, y north, z up).
    #[default]
    World,
    /// Camera frame (x right, y down, z forward).
    Camera,
}

/// Range noise model: the range `r` of a point from the sensor becomes
/// `r' = r + n`, `n ~ N(0, sigma_m² + (sigma_rel · r)²)`, along the ray
/// (the direction is kept).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RangeNoise {
    /// Constant standard deviation, metres.
    pub sigma_m: f64,
    /// Standard deviation proportional to the range (e.g. 0.001 = 1 mm/m).
    pub sigma_rel: f64,
}

impl RangeNoise {
    /// The noisy range for draw `rng`.
    pub(crate) fn apply(&self, r: f64, rng: &mut SplitMix64) -> f64 {
        let var = self.sigma_m * self.sigma_m + (self.sigma_rel * r).powi(2);
        if var > 0.0 {
            r + var.sqrt() * rng.normal()
        } else {
            r
        }
    }

    fn validate(&self) -> Result<()> {
        if !(self.sigma_m.is_finite()
            && self.sigma_m >= 0.0
            && self.sigma_rel.is_finite()
            && self.sigma_rel >= 0.0)
        {
            return Err(Error::params(format!(
                "range noise sigmas ({}, {}) must be finite and >= 0",
                self.sigma_m, self.sigma_rel
            )));
        }
        Ok(())
    }
}

/// Parameters of [`visible_cloud`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CloudParams {
    /// Pixel step in both directions (1 = every pixel; 0 is treated as 1).
    pub stride: usize,
    /// Frame of the output points.
    pub frame: CloudFrame,
    /// Range noise (none by default).
    pub range_noise: RangeNoise,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for CloudParams {
    fn default() -> Self {
        Self {
            stride: 1,
            frame: CloudFrame::World,
            range_noise: RangeNoise::default(),
            seed: 0,
        }
    }
}

/// ASPRS LAS class of a land-cover label (1 unclassified, 2 ground, 3 low
/// vegetation, 5 high vegetation, 6 building, 9 water, 11 road surface).
pub fn asprs_class(label: u8) -> u8 {
    match LandCover::from_value(label) {
        LandCover::Unknown => 1,
        LandCover::Grass | LandCover::Field => 3,
        LandCover::Forest => 5,
        LandCover::Water => 9,
        LandCover::Road => 11,
        LandCover::Building => 6,
        LandCover::Bare | LandCover::Paved => 2,
    }
}

/// The visible-surface point cloud of a rendered frame: one point per
/// `stride`-th pixel (rows and columns) with a finite depth, in row-major
/// order, with the pixel's colour (`value * 257`) and the ASPRS class of its
/// label ([`asprs_class`]). Range noise (see [`RangeNoise`]) is keyed by
/// `(seed, pixel index)`. Invalid noise parameters give an empty cloud.
pub fn visible_cloud(
    out: &RenderOutput,
    pose: &Pose,
    k: &Intrinsics,
    params: &CloudParams,
) -> PointCloud {
    if params.range_noise.validate().is_err() {
        return PointCloud::default();
    }
    let cam = Camera::new(pose, k);
    let stride = params.stride.max(1);
    let (w, h) = (out.depth.width, out.depth.height);
    let mut positions = Vec::new();
    let mut colors = Vec::new();
    let mut classes = Vec::new();
    for r in (0..h).step_by(stride) {
        for c in (0..w).step_by(stride) {
            let Some(z) = out.depth.get(c, r, 0).map(f64::from) else {
                continue;
            };
            if !z.is_finite() {
                continue;
            }
            let (u, v) = (c as f64 + 0.5, r as f64 + 0.5);
            let pc = [(u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z];
            let range = (pc[0] * pc[0] + pc[1] * pc[1] + pc[2] * pc[2]).sqrt();
            let mut rng = SplitMix64::keyed(params.seed, (r * w + c) as u64);
            let noisy = params.range_noise.apply(range, &mut rng);
            let f = if range > 0.0 { noisy / range } else { 1.0 };
            let pc = [pc[0] * f, pc[1] * f, pc[2] * f];
            positions.push(match params.frame {
                CloudFrame::Camera => pc,
                CloudFrame::World => {
                    // x_w = Rᵀ (x_c - t) = C + Rᵀ x_c.
                    let rm = &cam.r;
                    [
                        cam.c[0] + rm[0][0] * pc[0] + rm[1][0] * pc[1] + rm[2][0] * pc[2],
                        cam.c[1] + rm[0][1] * pc[0] + rm[1][1] * pc[1] + rm[2][1] * pc[2],
                        cam.c[2] + rm[0][2] * pc[0] + rm[1][2] * pc[1] + rm[2][2] * pc[2],
                    ]
                }
            });
            let col = |b: usize| PointCloud::color8_to_16(out.rgb.get(c, r, b).unwrap_or(0));
            colors.push([col(0), col(1), col(2)]);
            classes.push(asprs_class(out.labels.get(c, r, 0).unwrap_or(0)));
        }
    }
    PointCloud {
        positions,
        colors: Some(colors),
        classification: Some(classes),
        ..PointCloud::default()
    }
}

#[cfg(test)]
mod tests;

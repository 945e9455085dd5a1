//! The fine stage for a camera-only frame: keypoints of the frame matched
//! to keypoints of a georeferenced map picture (orthophoto), lifted to 3D
//! through the map's georeference and elevation, and the frame's 6-DoF
//! pose solved from those 2D-3D correspondences.

use crate::detector::Detector;
use crate::gray;
use crate::matcher::{BestTwo, Match, MatchParams, dot, match_features_guided};
use crate::pnp::{self, CameraPose, Correspondences, RansacParams};
use crate::sift::{self, Features, SiftParams};
use crate::{Error, Result};
use skyloc_core::camera::{BrownDistortion, Intrinsics};
use skyloc_core::crs::Crs;
use skyloc_core::elevation::ElevationModel;
use skyloc_core::pose::Pose;
use skyloc_core::raster::{GeoTransform, Raster};

/// Half a pixel: keypoints are at pixel centres, georeferences at corners.
const PIXEL_CENTRE: f64 = 0.5;
/// Guided matching keeps frame keypoints whose scale is within this range
/// of the scale a map keypoint should have in the frame.
const GUIDED_SCALE_MIN: f64 = 0.5;
const GUIDED_SCALE_MAX: f64 = 2.0;
/// Maps smaller than this (longer side, pixels) are enlarged before
/// detection: Brighton's 212-pixel ortho doubles (measured in docs/MATCH.md).
const DEFAULT_MAP_UPSCALE_BELOW: usize = 400;
/// Lowe's ratio for frame-to-map matching: looser than his 0.8, since the
/// rotation / scale vote and the pose check follow (measured in
/// docs/MATCH.md).
const DEFAULT_RATIO: f32 = 0.85;
/// Default reach of the fill of missing DSM heights, DSM pixels.
const DEFAULT_FILL_PX: usize = 16;
/// Default quantiles of the frame's contrast stretch.
const DEFAULT_STRETCH: [f32; 2] = [0.01, 0.99];
/// Only frames whose quantile range is narrower than this are stretched
/// (dark or hazy ones): stretching the well-exposed Brighton photos moved
/// one of them from 1.1 m / 1.7 deg to 2.4 m / 4.4 deg.
const STRETCH_BELOW_RANGE: f32 = 0.5;
/// Relative tolerance of "the same pixel size" between map tiles.
const SAME_PIXEL_SIZE: f64 = 1e-6;

/// A CRS in words: its EPSG code, else its WKT name.
fn crs_label(c: &Crs) -> String {
    match (c.epsg, c.name()) {
        (Some(code), _) => format!("EPSG:{code}"),
        (None, Some(name)) => name.to_string(),
        (None, None) => "unnamed CRS".to_string(),
    }
}

/// Where the ground is under the map.
#[derive(Debug, Clone)]
pub enum Elevation {
    /// A surface model (band 0, map units, nodata honoured), in the map's
    /// CRS.
    Surface(Raster<f32>),
    /// A surface model in tiles (each as [`Self::Surface`]): a height
    /// comes from the first tile that has one.
    Tiles(Vec<Raster<f32>>),
    /// A horizontal ground plane at this height.
    Constant(f64),
}

impl Elevation {
    fn surfaces(&self) -> &[Raster<f32>] {
        match self {
            Self::Surface(r) => std::slice::from_ref(r),
            Self::Tiles(t) => t,
            Self::Constant(_) => &[],
        }
    }

    fn height_at(&self, x: f64, y: f64) -> Option<f64> {
        match self {
            Self::Constant(h) => Some(*h),
            _ => self.surfaces().iter().find_map(|r| r.height_at(x, y)),
        }
    }

    /// [`nearest_height`] in the tile whose extent holds `(x, y)`.
    fn nearest_height(&self, x: f64, y: f64, reach: usize) -> Option<f64> {
        self.surfaces()
            .iter()
            .filter(|r| {
                r.map_bounds().is_some_and(|(lo, hi)| {
                    (lo[0]..=hi[0]).contains(&x) && (lo[1]..=hi[1]).contains(&y)
                })
            })
            .find_map(|r| nearest_height(r, x, y, reach))
    }
}

/// The mean of the valid heights on the nearest square ring around map
/// point `(x, y)` that has any, searching out to `reach` pixels.
fn nearest_height(dsm: &Raster<f32>, x: f64, y: f64, reach: usize) -> Option<f64> {
    let [c, r] = dsm.geo?.map_to_pixel(x, y)?;
    if !(c.is_finite() && r.is_finite()) {
        return None;
    }
    let (c, r) = (c.floor() as isize, r.floor() as isize);
    let (w, h) = (dsm.width as isize, dsm.height as isize);
    for ring in 1..=reach as isize {
        let (mut sum, mut n) = (0.0, 0usize);
        for dr in -ring..=ring {
            for dc in -ring..=ring {
                if dr.abs() != ring && dc.abs() != ring {
                    continue;
                }
                let (cc, rr) = (c + dc, r + dr);
                if cc < 0 || rr < 0 || cc >= w || rr >= h {
                    continue;
                }
                let z = dsm.data[(rr as usize * dsm.width + cc as usize) * dsm.bands];
                if dsm.is_valid(z) {
                    sum += f64::from(z);
                    n += 1;
                }
            }
        }
        if n > 0 {
            return Some(sum / n as f64);
        }
    }
    None
}

/// Settings of the map side.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MapParams {
    /// The detector on the map picture.
    pub sift: SiftParams,
    /// Enlarge a map picture whose longer side is below this many pixels
    /// by the smallest integer factor that reaches it, before detection
    /// (0: never). A small, coarse ortho against a sharp frame finds more
    /// keypoints at the scales the frame shares with it when enlarged;
    /// the detector's own doubling (`sift.upsample_below`) comes on top.
    pub upscale_below: usize,
    /// Where the surface model has no data under a keypoint, take the
    /// mean of the nearest valid heights within this many DSM pixels (the
    /// ragged edges of photogrammetric DSMs); farther keypoints are
    /// dropped. 0 drops every keypoint without data.
    pub fill_missing_px: usize,
}

impl Default for MapParams {
    fn default() -> Self {
        Self {
            sift: SiftParams {
                max_features: 0,
                ..SiftParams::default()
            },
            upscale_below: DEFAULT_MAP_UPSCALE_BELOW,
            fill_missing_px: DEFAULT_FILL_PX,
        }
    }
}

/// A map picture prepared for matching: its keypoints, each lifted to a 3D
/// map point. Build it once and locate many frames against it.
#[derive(Debug, Clone)]
pub struct MapImage {
    /// Keypoints with a 3D point (map picture pixels).
    pub features: Features,
    /// The 3D map point of each keypoint (map CRS: x, y, height).
    pub points: Vec<[f64; 3]>,
    /// The map picture's georeference.
    pub geo: GeoTransform,
    /// The map's CRS, when it states one.
    pub crs: Option<Crs>,
    /// Size of the map picture, pixels.
    pub size: [usize; 2],
    /// Keypoints the detector found before lifting (some fall where the
    /// elevation has no data).
    pub detected: usize,
}

impl MapImage {
    /// Detect and lift the keypoints of `ortho` (georeferenced; alpha or
    /// nodata marks where it has no picture) over `elevation`.
    ///
    /// Errors when the map has no georeference or no valid pixel, or when
    /// a surface model states a CRS other than the map's.
    pub fn new(ortho: &Raster<u8>, elevation: &Elevation, params: &MapParams) -> Result<Self> {
        Self::with_detector(ortho, elevation, params, &params.sift)
    }

    /// [`MapImage::new`] with another detector than `params.sift` (the
    /// frames must then be described by the same one:
    /// [`frame_features_with`]).
    pub fn with_detector(
        ortho: &Raster<u8>,
        elevation: &Elevation,
        params: &MapParams,
        detector: &dyn Detector,
    ) -> Result<Self> {
        let geo = ortho.geo.ok_or_else(|| {
            Error::input("the map has no georeference (no GeoTIFF tags, no world file)")
        })?;
        for dsm in elevation.surfaces() {
            if let (Some(a), Some(b)) = (&ortho.crs, &dsm.crs)
                && a.same_as(b) == Some(false)
            {
                return Err(Error::input(format!(
                    "the elevation is in another CRS ({}) than the map ({})",
                    crs_label(b),
                    crs_label(a)
                )));
            }
            if dsm.geo.is_none() {
                return Err(Error::input("the elevation model has no georeference"));
            }
        }
        let (gray, mask) = gray::from_raster(ortho)?;
        let long = gray.width.max(gray.height);
        let factor = if params.upscale_below > long {
            params.upscale_below.div_ceil(long)
        } else {
            1
        };
        let found = if factor == 1 {
            detector.detect(&gray, Some(&mask))?
        } else {
            let f = factor as f32;
            let big = gray::resize(&gray, f);
            let big_mask: Vec<bool> = (0..big.height)
                .flat_map(|y| (0..big.width).map(move |x| (x, y)))
                .map(|(x, y)| {
                    let sx = (((x as f32 + 0.5) / f).floor() as usize).min(gray.width - 1);
                    let sy = (((y as f32 + 0.5) / f).floor() as usize).min(gray.height - 1);
                    mask[sy * gray.width + sx]
                })
                .collect();
            let mut d = detector.detect(&big, Some(&big_mask))?;
            for kp in &mut d.keypoints {
                kp.x = (kp.x + 0.5) / f - 0.5;
                kp.y = (kp.y + 0.5) / f - 0.5;
                kp.scale /= f;
            }
            d
        };
        let mut points = Vec::with_capacity(found.len());
        let features = found.filter(|_, kp| {
            let [x, y] = geo.pixel_to_map(
                f64::from(kp.x) + PIXEL_CENTRE,
                f64::from(kp.y) + PIXEL_CENTRE,
            );
            let z = elevation
                .height_at(x, y)
                .or_else(|| elevation.nearest_height(x, y, params.fill_missing_px));
            match z {
                Some(z) if z.is_finite() => {
                    points.push([x, y, z]);
                    true
                }
                _ => false,
            }
        });
        Ok(Self {
            features,
            points,
            geo,
            crs: ortho.crs.clone(),
            size: [ortho.width, ortho.height],
            detected: found.len(),
        })
    }

    /// One map picture from the keypoints of several (the tiles of one
    /// map, at one pixel size) that lie within `reach` of `centre`
    /// (horizontally, map units): the window a frame near `centre` is
    /// matched against. Its georeference is north-up over the window's
    /// keypoints, with the tiles' pixel size; keypoint pixels are
    /// re-expressed in it.
    ///
    /// Errors when the tiles differ in pixel size or CRS; an empty window
    /// when no keypoint is near.
    pub fn window(parts: &[MapImage], centre: [f64; 2], reach: f64) -> Result<MapImage> {
        let first = parts
            .first()
            .ok_or_else(|| Error::input("a map window needs at least one map tile"))?;
        let [sx, sy] = first.geo.pixel_size();
        for p in parts {
            let [px, py] = p.geo.pixel_size();
            let same = |a: f64, b: f64| (a - b).abs() <= SAME_PIXEL_SIZE * a.abs().max(b.abs());
            if !(same(px, sx) && same(py, sy)) {
                return Err(Error::input(format!(
                    "map tiles at different pixel sizes ({sx} x {sy} and {px} x {py}): resample them to one"
                )));
            }
            if let (Some(a), Some(b)) = (&first.crs, &p.crs)
                && a.same_as(b) == Some(false)
            {
                return Err(Error::input(format!(
                    "map tiles in different CRSs ({} and {})",
                    crs_label(a),
                    crs_label(b)
                )));
            }
        }
        let r2 = reach * reach;
        let near = |q: &[f64; 3]| (q[0] - centre[0]).powi(2) + (q[1] - centre[1]).powi(2) <= r2;
        let mut features = Features::default();
        let mut points = Vec::new();
        for p in parts {
            let part = p.features.filter(|i, _| near(&p.points[i]));
            points.extend(p.points.iter().filter(|q| near(q)).copied());
            features.keypoints.extend(part.keypoints);
            features.descriptors.extend(part.descriptors);
        }
        let (x0, y1) = (centre[0] - reach, centre[1] + reach);
        let geo = GeoTransform::north_up(x0, y1, sx, sy);
        for (kp, q) in features.keypoints.iter_mut().zip(&points) {
            if let Some([c, r]) = geo.map_to_pixel(q[0], q[1]) {
                kp.x = (c - PIXEL_CENTRE) as f32;
                kp.y = (r - PIXEL_CENTRE) as f32;
            }
        }
        let side = |s: f64| (2.0 * reach / s).ceil().max(0.0) as usize;
        Ok(MapImage {
            detected: features.len(),
            features,
            points,
            geo,
            crs: first.crs.clone(),
            size: [side(sx), side(sy)],
        })
    }
}

/// A position prior: the camera is within `radius` (map units,
/// horizontally) of `xy`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Prior {
    /// Prior camera position (map x, y).
    pub xy: [f64; 2],
    /// Largest horizontal distance of the camera from `xy`.
    pub radius: f64,
}

/// Settings of [`locate`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LocateParams {
    /// The detector on the frame.
    pub sift: SiftParams,
    /// Frames whose longer side exceeds this are shrunk to it first
    /// (pixels; 0 never shrinks).
    pub frame_max_side: usize,
    /// Stretch the frame's grey `[lo, hi]` quantiles to `[0, 1]` before
    /// detection when they span less than half the range (dark or hazy
    /// frames; see [`gray::stretch`]). `None` keeps the grey as it is.
    pub stretch: Option<[f32; 2]>,
    /// Descriptor matching.
    pub matching: MatchParams,
    /// Robust pose.
    pub ransac: RansacParams,
    /// Fewest matches worth solving.
    pub min_matches: usize,
    /// Fewest inliers for a pose.
    pub min_inliers: usize,
    /// Lowest inlier share of the matches for a pose.
    pub min_inlier_ratio: f64,
    /// Smallest share of the frame the inliers' bounding box must cover.
    pub min_spread: f64,
    /// Largest one-sigma position uncertainty accepted (map units).
    pub max_position_sigma: f64,
    /// Optional position prior.
    pub prior: Option<Prior>,
    /// With a prior: how far from the camera the ground it sees can reach
    /// (map units); map keypoints farther than `radius + view_reach` from
    /// the prior are not compared.
    pub view_reach: f64,
    /// Guided matching rounds after the first pose: map keypoints are
    /// projected through the pose and matched to frame keypoints near
    /// where they land (at a consistent scale), then the pose is solved
    /// again. More verified matches, a better pose.
    pub guided_rounds: usize,
    /// Fewest inliers of a pose worth guiding from.
    pub guided_min_seed: usize,
    /// How far from its projection a map keypoint's match may lie, pixels.
    pub guided_radius_px: f64,
    /// Ratio test among the candidates near a projection.
    pub guided_ratio: f32,
    /// Keep only the matches that agree with the dominant in-plane
    /// rotation and scale change between frame and map (Lowe's Hough
    /// step): a frame seen from above turns and scales all its
    /// keypoints alike, so the true matches cluster. `None` keeps all.
    pub consistency: Option<Consistency>,
}

/// The window of [`LocateParams::consistency`] around the dominant
/// rotation and scale change.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Consistency {
    /// Largest difference from the dominant rotation, degrees.
    pub angle_deg: f64,
    /// Largest difference from the dominant log2 scale ratio, octaves.
    pub octaves: f64,
}

impl Default for Consistency {
    fn default() -> Self {
        Self {
            angle_deg: 30.0,
            octaves: 1.0,
        }
    }
}

impl Default for LocateParams {
    fn default() -> Self {
        Self {
            sift: SiftParams::default(),
            frame_max_side: 1600,
            stretch: Some(DEFAULT_STRETCH),
            matching: MatchParams {
                ratio: DEFAULT_RATIO,
                ..MatchParams::default()
            },
            ransac: RansacParams::default(),
            min_matches: 12,
            min_inliers: 12,
            min_inlier_ratio: 0.05,
            min_spread: 0.02,
            max_position_sigma: 10.0,
            prior: None,
            view_reach: 200.0,
            guided_rounds: 2,
            guided_min_seed: 6,
            guided_radius_px: 16.0,
            guided_ratio: 0.9,
            consistency: Some(Consistency::default()),
        }
    }
}

/// Why no pose was returned.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Failure {
    /// Fewer matches than `min_matches`.
    TooFewMatches {
        /// Matches found.
        found: usize,
        /// Matches needed.
        needed: usize,
    },
    /// No hypothesis reached `min_inliers`.
    TooFewInliers {
        /// Inliers of the best hypothesis.
        found: usize,
        /// Inliers needed.
        needed: usize,
    },
    /// The inliers are too small a share of the matches.
    LowInlierRatio {
        /// Inliers over matches.
        ratio: f64,
        /// The lowest accepted.
        needed: f64,
    },
    /// The inliers cover too little of the frame to fix the pose.
    DegenerateSpread {
        /// Share of the frame covered by the inliers' bounding box.
        spread: f64,
        /// The smallest accepted.
        needed: f64,
    },
    /// The pose is too uncertain.
    Uncertain {
        /// One-sigma position uncertainty (map units).
        position_sigma: f64,
        /// The largest accepted.
        limit: f64,
    },
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::TooFewMatches { found, needed } => {
                write!(f, "too few matches: {found} (need {needed})")
            }
            Self::TooFewInliers { found, needed } => {
                write!(f, "too few inliers: {found} (need {needed})")
            }
            Self::LowInlierRatio { ratio, needed } => {
                write!(
                    f,
                    "low inlier ratio: {:.1} % (need {:.1} %)",
                    ratio * 100.0,
                    needed * 100.0
                )
            }
            Self::DegenerateSpread { spread, needed } => write!(
                f,
                "degenerate spread: inliers cover {:.1} % of the frame (need {:.1} %)",
                spread * 100.0,
                needed * 100.0
            ),
            Self::Uncertain {
                position_sigma,
                limit,
            } => {
                write!(
                    f,
                    "uncertain: position sigma {position_sigma:.2} (limit {limit:.2})"
                )
            }
        }
    }
}

/// One 2D-2D-3D correspondence, for pictures and diagnostics.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Correspondence {
    /// Frame pixel (pixel-centre convention).
    pub frame: [f32; 2],
    /// Map picture pixel.
    pub map: [f32; 2],
    /// The lifted map point.
    pub point: [f64; 3],
    /// Whether the final pose counts it as an inlier.
    pub inlier: bool,
}

/// The outcome of [`locate`].
#[derive(Debug, Clone, PartialEq)]
pub struct LocateResult {
    /// The world-to-camera pose, when one was found.
    pub pose: Option<Pose>,
    /// Why not, otherwise.
    pub failure: Option<Failure>,
    /// Frame keypoints.
    pub frame_keypoints: usize,
    /// Map keypoints compared (inside the prior's reach, when given).
    pub map_keypoints: usize,
    /// Matches that passed the ratio and mutual tests.
    pub matches: usize,
    /// Inliers of the best pose (also on failure, when solved).
    pub inliers: usize,
    /// RMS reprojection error of the inliers, pixels.
    pub rmse_px: f64,
    /// One-sigma position uncertainty, map units.
    pub position_sigma: f64,
    /// One-sigma rotation uncertainty, degrees.
    pub rotation_sigma_deg: f64,
    /// The matches, with inlier flags.
    pub correspondences: Vec<Correspondence>,
    /// Hypotheses drawn.
    pub iterations: usize,
}

impl LocateResult {
    /// The camera centre in map coordinates.
    pub fn centre(&self) -> Option<[f64; 3]> {
        self.pose.map(|p| p.camera_center())
    }
}

/// Check that a frame fits its intrinsics.
fn check_frame(frame: &Raster<u8>, k: &Intrinsics) -> Result<()> {
    if frame.width != k.width as usize || frame.height != k.height as usize {
        return Err(Error::input(format!(
            "the intrinsics are for {} x {} pixels but the image is {} x {}",
            k.width, k.height, frame.width, frame.height
        )));
    }
    Ok(())
}

/// Bins of the rotation / scale vote: the window's half-widths.
fn consistent_matches(
    frame: &Features,
    map: &Features,
    matches: Vec<Match>,
    c: &Consistency,
) -> Vec<Match> {
    // Keypoints without scale and orientation (a learned detector) give
    // no vote.
    if matches.is_empty()
        || !(c.angle_deg > 0.0 && c.octaves > 0.0)
        || !(frame.oriented() && map.oriented())
    {
        return matches;
    }
    let vote = |m: &Match| {
        let (a, b) = (frame.keypoints[m.query], map.keypoints[m.train]);
        let da = f64::from(sift::angle_difference(b.angle, a.angle)).to_degrees();
        let ds = (f64::from(a.scale) / f64::from(b.scale)).log2();
        (da, ds)
    };
    let votes: Vec<(f64, f64)> = matches.iter().map(vote).collect();
    // Each match's support: the matches within the window around it; the
    // best-supported match's window is the dominant one (ties: lowest
    // index, so the choice is deterministic).
    let within = |a: (f64, f64), b: (f64, f64)| {
        let mut d = (a.0 - b.0).abs() % 360.0;
        if d > 180.0 {
            d = 360.0 - d;
        }
        d <= c.angle_deg && (a.1 - b.1).abs() <= c.octaves
    };
    let mut best = (0usize, 0usize);
    for (i, &vi) in votes.iter().enumerate() {
        let support = votes.iter().filter(|&&vj| within(vi, vj)).count();
        if support > best.1 {
            best = (i, support);
        }
    }
    let centre = votes[best.0];
    matches
        .into_iter()
        .zip(&votes)
        .filter(|(_, v)| within(centre, **v))
        .map(|(m, _)| m)
        .collect()
}

/// The matches as correspondences (inlier flags unset).
fn correspondences(features: &Features, map: &MapImage, matches: &[Match]) -> Vec<Correspondence> {
    matches
        .iter()
        .map(|m| {
            let kp = features.keypoints[m.query];
            let mk = map.features.keypoints[m.train];
            Correspondence {
                frame: [kp.x, kp.y],
                map: [mk.x, mk.y],
                point: map.points[m.train],
                inlier: false,
            }
        })
        .collect()
}

/// One frame against one map, in a local frame centred on `origin`.
struct Problem<'a> {
    features: &'a Features,
    map: &'a MapImage,
    intrinsics: &'a Intrinsics,
    distortion: &'a BrownDistortion,
    origin: [f64; 3],
}

impl Problem<'_> {
    fn local(&self, p: [f64; 3]) -> [f64; 3] {
        [
            p[0] - self.origin[0],
            p[1] - self.origin[1],
            p[2] - self.origin[2],
        ]
    }

    /// Robust pose from `matches` (local coordinates).
    fn solve(
        &self,
        matches: &[Match],
        ransac: &RansacParams,
        accept: &dyn Fn(&CameraPose) -> bool,
    ) -> Result<Option<pnp::PnpResult>> {
        let mut observations = Vec::with_capacity(matches.len());
        let mut points = Vec::with_capacity(matches.len());
        for m in matches {
            let kp = self.features.keypoints[m.query];
            // Pixel-centre keypoints to the corner convention of the intrinsics.
            let px = [
                f64::from(kp.x) + PIXEL_CENTRE,
                f64::from(kp.y) + PIXEL_CENTRE,
            ];
            let und = self
                .distortion
                .undistort_pixel(self.intrinsics, px)
                .unwrap_or(px);
            observations.push(self.intrinsics.pixel_to_normalised(und));
            points.push(self.local(self.map.points[m.train]));
        }
        let corr = Correspondences {
            observations: &observations,
            points: &points,
            focal: [self.intrinsics.fx, self.intrinsics.fy],
        };
        pnp::solve(&corr, ransac, accept)
    }

    /// Map keypoints projected through `cam` (local) and matched to the
    /// frame keypoints near their projection at a consistent scale; each
    /// map keypoint keeps its best frame keypoint.
    fn guided_matches(&self, cam: &CameraPose, near: &[bool], params: &LocateParams) -> Vec<Match> {
        let k = self.intrinsics;
        let [gx, gy] = self.map.geo.pixel_size();
        let map_gsd = 0.5 * (gx + gy);
        let radius = params.guided_radius_px;
        let cell = radius.max(1.0);
        let cols = (f64::from(k.width) / cell).ceil() as usize + 1;
        let rows = (f64::from(k.height) / cell).ceil() as usize + 1;
        // Projected map keypoints: (pixel, expected frame scale), bucketed.
        let mut grid: Vec<Vec<(usize, [f64; 2], f64)>> = vec![Vec::new(); cols * rows];
        for (j, &ok) in near.iter().enumerate() {
            if !ok {
                continue;
            }
            let p = cam.to_camera(self.local(self.map.points[j]));
            if p[2] <= 0.0 {
                continue;
            }
            let ideal = k.normalised_to_pixel([p[0] / p[2], p[1] / p[2]]);
            let px = self.distortion.distort_pixel(k, ideal);
            let (u, v) = (px[0] - PIXEL_CENTRE, px[1] - PIXEL_CENTRE);
            if !(u >= 0.0 && v >= 0.0 && u < f64::from(k.width) && v < f64::from(k.height)) {
                continue;
            }
            let scale = f64::from(self.map.features.keypoints[j].scale) * map_gsd * k.fx / p[2];
            grid[(v / cell) as usize * cols + (u / cell) as usize].push((j, [u, v], scale));
        }
        let mut best_for_map: std::collections::BTreeMap<usize, Match> =
            std::collections::BTreeMap::new();
        for (i, kp) in self.features.keypoints.iter().enumerate() {
            let (u, v) = (f64::from(kp.x), f64::from(kp.y));
            let (cu, cv) = ((u / cell) as isize, (v / cell) as isize);
            let da = self.features.descriptor(i);
            let mut top = BestTwo::NONE;
            for gy_ in cv - 1..=cv + 1 {
                for gx_ in cu - 1..=cu + 1 {
                    if gx_ < 0 || gy_ < 0 || gx_ as usize >= cols || gy_ as usize >= rows {
                        continue;
                    }
                    for &(j, [pu, pv], scale) in &grid[gy_ as usize * cols + gx_ as usize] {
                        // Scale-less keypoints (a learned detector) skip
                        // the scale test.
                        let ratio = f64::from(kp.scale) / scale;
                        let scaled = kp.scale > 0.0 && scale > 0.0;
                        if (pu - u).powi(2) + (pv - v).powi(2) > radius * radius
                            || (scaled && !(GUIDED_SCALE_MIN..=GUIDED_SCALE_MAX).contains(&ratio))
                        {
                            continue;
                        }
                        top.offer(j, dot(da, self.map.features.descriptor(j)));
                    }
                }
            }
            let Some(m) = top.ratio_match(i, params.guided_ratio, params.matching.max_distance)
            else {
                continue;
            };
            best_for_map
                .entry(m.train)
                .and_modify(|old| {
                    if m.distance < old.distance {
                        *old = m;
                    }
                })
                .or_insert(m);
        }
        let mut out: Vec<Match> = best_for_map.into_values().collect();
        out.sort_by_key(|m| m.query);
        out
    }
}

/// Detect the frame's keypoints (in frame pixels, shrunk first when the
/// frame is larger than `frame_max_side`).
pub fn frame_features(frame: &Raster<u8>, params: &LocateParams) -> Result<Features> {
    frame_features_with(frame, params, &params.sift)
}

/// [`frame_features`] with another detector than `params.sift` (the one
/// the map was described with: [`MapImage::with_detector`]).
pub fn frame_features_with(
    frame: &Raster<u8>,
    params: &LocateParams,
    detector: &dyn Detector,
) -> Result<Features> {
    let (mut g, mask) = gray::from_raster(frame)?;
    if let Some([lo, hi]) = params.stretch {
        gray::stretch(&mut g, &mask, lo, hi, STRETCH_BELOW_RANGE);
    }
    let long = g.width.max(g.height);
    if params.frame_max_side > 0 && long > params.frame_max_side {
        let factor = params.frame_max_side as f32 / long as f32;
        let small = gray::resize(&g, factor);
        let mut f = detector.detect(&small, None)?;
        for kp in &mut f.keypoints {
            kp.x = (kp.x + 0.5) / factor - 0.5;
            kp.y = (kp.y + 0.5) / factor - 0.5;
            kp.scale /= factor;
        }
        let mask_ok = |kp: &sift::Keypoint| {
            let (x, y) = (
                kp.x.round().max(0.0) as usize,
                kp.y.round().max(0.0) as usize,
            );
            mask.get(y.min(g.height - 1) * g.width + x.min(g.width - 1))
                .copied()
                .unwrap_or(false)
        };
        Ok(f.filter(|_, kp| mask_ok(kp)))
    } else {
        detector.detect(&g, Some(&mask))
    }
}

/// Localise `frame` (camera `intrinsics`, `distortion`) against `map`.
///
/// Errors only for bad input (the frame does not fit the intrinsics, bad
/// parameters); a frame that cannot be localised returns a result with
/// `pose: None` and the [`Failure`].
pub fn locate(
    frame: &Raster<u8>,
    intrinsics: &Intrinsics,
    distortion: &BrownDistortion,
    map: &MapImage,
    params: &LocateParams,
) -> Result<LocateResult> {
    locate_with(frame, intrinsics, distortion, map, params, &params.sift)
}

/// [`locate`] with another detector than `params.sift` (the one the map
/// was described with: [`MapImage::with_detector`]).
pub fn locate_with(
    frame: &Raster<u8>,
    intrinsics: &Intrinsics,
    distortion: &BrownDistortion,
    map: &MapImage,
    params: &LocateParams,
    detector: &dyn Detector,
) -> Result<LocateResult> {
    check_frame(frame, intrinsics)?;
    intrinsics.validate()?;
    let features = frame_features_with(frame, params, detector)?;
    locate_features(&features, intrinsics, distortion, map, params)
}

/// [`locate`] from frame features already detected (frame pixels).
pub fn locate_features(
    features: &Features,
    intrinsics: &Intrinsics,
    distortion: &BrownDistortion,
    map: &MapImage,
    params: &LocateParams,
) -> Result<LocateResult> {
    if let Some(p) = &params.prior
        && !(p.radius > 0.0 && p.xy.iter().all(|v| v.is_finite()))
    {
        return Err(Error::input(format!(
            "the prior needs a finite position and a radius > 0, got {p:?}"
        )));
    }
    let reach2 = params.prior.map(|p| (p.radius + params.view_reach).powi(2));
    let near: Vec<bool> = map
        .points
        .iter()
        .map(|x| match (params.prior, reach2) {
            (Some(p), Some(r2)) => (x[0] - p.xy[0]).powi(2) + (x[1] - p.xy[1]).powi(2) <= r2,
            _ => true,
        })
        .collect();
    let map_keypoints = near.iter().filter(|&&b| b).count();
    let mut matches: Vec<Match> =
        match_features_guided(features, &map.features, &params.matching, &|_, j| near[j])?;
    if let Some(c) = &params.consistency {
        matches = consistent_matches(features, &map.features, matches, c);
    }
    let mut result = LocateResult {
        pose: None,
        failure: None,
        frame_keypoints: features.len(),
        map_keypoints,
        matches: matches.len(),
        inliers: 0,
        rmse_px: f64::NAN,
        position_sigma: f64::NAN,
        rotation_sigma_deg: f64::NAN,
        correspondences: Vec::new(),
        iterations: 0,
    };
    if matches.len() < params.min_matches.max(4) {
        result.failure = Some(Failure::TooFewMatches {
            found: matches.len(),
            needed: params.min_matches.max(4),
        });
        result.correspondences = correspondences(features, map, &matches);
        return Ok(result);
    }
    // Centre the world points: UTM coordinates are large.
    let origin = {
        let n = matches.len() as f64;
        let s = matches
            .iter()
            .map(|m| map.points[m.train])
            .fold([0.0; 3], |a, p| [a[0] + p[0], a[1] + p[1], a[2] + p[2]]);
        [s[0] / n, s[1] / n, s[2] / n]
    };
    let problem = Problem {
        features,
        map,
        intrinsics,
        distortion,
        origin,
    };
    let ground_top = matches
        .iter()
        .map(|m| map.points[m.train][2] - origin[2])
        .fold(f64::NEG_INFINITY, f64::max);
    let prior_local = params
        .prior
        .map(|p| ([p.xy[0] - origin[0], p.xy[1] - origin[1]], p.radius));
    // A hypothesis must put the camera above the highest matched point and
    // (with a prior) inside its radius.
    let accept = |cam: &CameraPose| {
        cam.c[2] > ground_top
            && prior_local.is_none_or(|(xy, r)| {
                (cam.c[0] - xy[0]).powi(2) + (cam.c[1] - xy[1]).powi(2) <= r * r
            })
    };
    let mut current = matches;
    let Some(mut sol) = problem.solve(&current, &params.ransac, &accept)? else {
        result.failure = Some(Failure::TooFewInliers {
            found: 0,
            needed: params.min_inliers,
        });
        result.correspondences = correspondences(features, map, &current);
        return Ok(result);
    };
    for _ in 0..params.guided_rounds {
        if sol.inlier_count < params.guided_min_seed {
            break;
        }
        let guided = problem.guided_matches(&sol.camera, &near, params);
        if guided.len() < params.min_matches.max(4) {
            break;
        }
        match problem.solve(&guided, &params.ransac, &accept)? {
            Some(s2) if s2.inlier_count > sol.inlier_count => {
                sol = s2;
                current = guided;
            }
            _ => break,
        }
    }
    result.matches = current.len();
    result.correspondences = correspondences(features, map, &current);
    let matches = current;
    result.iterations = sol.iterations;
    result.inliers = sol.inlier_count;
    result.rmse_px = sol.rmse_px;
    result.position_sigma = sol.position_sigma();
    result.rotation_sigma_deg = sol.rotation_sigma_deg();
    for (c, &f) in result.correspondences.iter_mut().zip(&sol.inliers) {
        c.inlier = f;
    }
    let ratio = sol.inlier_count as f64 / matches.len() as f64;
    let spread = {
        let (mut lo, mut hi) = ([f32::INFINITY; 2], [f32::NEG_INFINITY; 2]);
        for c in result.correspondences.iter().filter(|c| c.inlier) {
            for k in 0..2 {
                lo[k] = lo[k].min(c.frame[k]);
                hi[k] = hi[k].max(c.frame[k]);
            }
        }
        f64::from((hi[0] - lo[0]).max(0.0) * (hi[1] - lo[1]).max(0.0))
            / (f64::from(intrinsics.width) * f64::from(intrinsics.height))
    };
    result.failure = if sol.inlier_count < params.min_inliers {
        Some(Failure::TooFewInliers {
            found: sol.inlier_count,
            needed: params.min_inliers,
        })
    } else if ratio < params.min_inlier_ratio {
        Some(Failure::LowInlierRatio {
            ratio,
            needed: params.min_inlier_ratio,
        })
    } else if spread < params.min_spread {
        Some(Failure::DegenerateSpread {
            spread,
            needed: params.min_spread,
        })
    } else if !(result.position_sigma <= params.max_position_sigma) {
        Some(Failure::Uncertain {
            position_sigma: result.position_sigma,
            limit: params.max_position_sigma,
        })
    } else {
        None
    };
    if result.failure.is_none() {
        let cam = CameraPose {
            r: sol.camera.r,
            c: [
                sol.camera.c[0] + origin[0],
                sol.camera.c[1] + origin[1],
                sol.camera.c[2] + origin[2],
            ],
        };
        result.pose = Some(cam.to_pose()?);
    }
    Ok(result)
}

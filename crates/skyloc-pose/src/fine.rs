//! The camera-only fine stage: the frame's keypoints matched to the map's
//! orthophoto keypoints (lifted to 3D through the DSM) and the pose solved
//! by PnP (skyloc-match), in windows of the map around candidate
//! positions: the coarse stage's retrieved tiles, its estimate, or a
//! prior's position. The pose with the most verified inliers wins:
//! geometric verification picks the right tile among the top `k` where
//! the descriptor similarity alone cannot.
//!
//! The map side is prepared once ([`MatchMap::build`]: every ortho tile's
//! keypoints, each with its 3D point); a window is a selection of them
//! ([`MapImage::window`]), so trying ten candidates costs ten matchings,
//! not ten detections.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use skyloc_core::camera::{BrownDistortion, Intrinsics};
use skyloc_core::pose::Pose;
use skyloc_core::raster::Raster;
use skyloc_io::raster::{read_f32, read_u8};
use skyloc_match::{Detector, Elevation, Features, LocateParams, MapImage, MapParams, Prior};

use crate::data::Rgb;
use crate::{Error, Result};

/// Default reach of a window around a candidate position, metres: a
/// candidate is a tile centre (up to half a tile diagonal from the
/// camera) and the frame sees ground up to its footprint's radius from
/// the camera.
pub const DEFAULT_WINDOW_REACH_M: f64 = 250.0;
/// Default number of inliers at which the search stops: a pose this well
/// supported is not beaten by another window in practice.
pub const DEFAULT_STOP_INLIERS: usize = 80;
/// Candidates closer than this share of the reach to a tried one are
/// skipped (their windows overlap almost wholly).
const SAME_CANDIDATE: f64 = 0.25;
/// Spacing of the sweep's windows, in window reaches: windows of reach
/// `r` spaced `1.5 r` overlap by a quarter of their side.
const SWEEP_STEP: f64 = 1.5;
/// Default cap on the sweep's windows.
const DEFAULT_MAX_SWEEP_WINDOWS: usize = 400;
/// Inliers at which [`MatchSummary::confidence`] reaches 1.
const CONFIDENT_INLIERS: f64 = 100.0;

/// A detector shared between the map and the frames of a run.
pub type SharedDetector = std::sync::Arc<dyn Detector + Send>;

/// The map prepared for matching: the keypoints of each ortho tile, and
/// the detector that found them (the frames are described by the same).
#[derive(Debug, Clone, Default)]
pub struct MatchMap {
    /// One prepared picture per ortho tile.
    pub tiles: Vec<MapImage>,
    /// The detector of map and frames; `None`: SIFT with the settings of
    /// [`FineParams::locate`].
    pub detector: Option<SharedDetector>,
}

impl MatchMap {
    /// Reads the ortho tiles (GeoTIFF, or an image with a world file) and
    /// the DSM tiles (float GeoTIFF, in the ortho's CRS) and prepares
    /// their keypoints. Tiles are prepared in parallel.
    pub fn build(ortho: &[PathBuf], dsm: &[PathBuf], params: &MapParams) -> Result<Self> {
        Self::build_with(ortho, dsm, params, None)
    }

    /// [`MatchMap::build`] with another detector than SIFT (a learned
    /// one, `skyloc_match::learned`).
    pub fn build_with(
        ortho: &[PathBuf],
        dsm: &[PathBuf],
        params: &MapParams,
        detector: Option<SharedDetector>,
    ) -> Result<Self> {
        if ortho.is_empty() {
            return Err(Error::param("ortho", "no ortho tile to match against"));
        }
        if dsm.is_empty() {
            return Err(Error::param("dsm", "matching needs the map's DSM"));
        }
        let surfaces = dsm
            .iter()
            .map(|p| read_f32(p).map_err(Error::from))
            .collect::<Result<Vec<Raster<f32>>>>()?;
        let elevation = Elevation::Tiles(surfaces);
        let tiles = ortho
            .par_iter()
            .map(|p| {
                let d: &dyn Detector = match &detector {
                    Some(d) => d.as_ref(),
                    None => &params.sift,
                };
                prepare(p, &elevation, params, d)
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { tiles, detector })
    }

    /// The frame's keypoints for [`match_frame`], by the map's detector
    /// (SIFT with `params.locate`'s settings when it has none).
    pub fn frame_keypoints(&self, image: &Rgb, params: &FineParams) -> Result<Features> {
        let raster = Raster::new(image.width, image.height, 3, image.data.clone())?;
        let d: &dyn Detector = match &self.detector {
            Some(d) => d.as_ref(),
            None => &params.locate.sift,
        };
        Ok(skyloc_match::frame_features_with(
            &raster,
            &params.locate,
            d,
        )?)
    }

    /// The detector's label (`sift`, or a learned model's digest).
    pub fn detector_label(&self) -> String {
        self.detector
            .as_ref()
            .map_or_else(|| "sift".to_owned(), |d| d.label())
    }

    /// The horizontal extent of the map's keypoints (min, max), `None`
    /// when there is none.
    pub fn extent(&self) -> Option<([f64; 2], [f64; 2])> {
        let mut it = self.tiles.iter().flat_map(|t| t.points.iter());
        let p = it.next()?;
        let (mut lo, mut hi) = ([p[0], p[1]], [p[0], p[1]]);
        for p in it {
            lo = [lo[0].min(p[0]), lo[1].min(p[1])];
            hi = [hi[0].max(p[0]), hi[1].max(p[1])];
        }
        Some((lo, hi))
    }

    /// Keypoints over all tiles.
    pub fn keypoints(&self) -> usize {
        self.tiles.iter().map(|t| t.features.len()).sum()
    }
}

fn prepare(
    path: &Path,
    elevation: &Elevation,
    params: &MapParams,
    detector: &dyn Detector,
) -> Result<MapImage> {
    let ortho = read_u8(path)?;
    MapImage::with_detector(&ortho, elevation, params, detector)
        .map_err(|e| Error::input(path, e.to_string()))
}

/// Settings of the fine matching stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FineParams {
    /// Detection, matching and robust pose in each window.
    pub locate: LocateParams,
    /// Most candidate windows tried per frame.
    pub max_candidates: usize,
    /// Reach of a window around its candidate, metres.
    pub window_reach_m: f64,
    /// Stop trying candidates once a pose has this many inliers.
    pub stop_inliers: usize,
    /// When no candidate gives a pose, sweep windows over the whole map
    /// (or the prior's disc) until one does: retrieval only orders the
    /// search, it cannot hide the right place.
    pub sweep: bool,
    /// Most windows of the sweep.
    pub max_sweep_windows: usize,
}

impl Default for FineParams {
    fn default() -> Self {
        Self {
            locate: LocateParams::default(),
            max_candidates: 10,
            window_reach_m: DEFAULT_WINDOW_REACH_M,
            stop_inliers: DEFAULT_STOP_INLIERS,
            sweep: true,
            max_sweep_windows: DEFAULT_MAX_SWEEP_WINDOWS,
        }
    }
}

/// What the fine matching stage did for one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MatchSummary {
    /// A pose was found (the [`LocateParams`] checks passed).
    pub accepted: bool,
    /// Why not, for the best window (a [`skyloc_match::Failure`] in words).
    pub reason: Option<String>,
    /// Index of the winning (or best) candidate in the order tried.
    pub candidate: usize,
    /// Its position (map x, y).
    pub candidate_xy: [f64; 2],
    /// Windows matched.
    pub tried: usize,
    /// Frame keypoints.
    pub frame_keypoints: usize,
    /// Map keypoints in the best window.
    pub map_keypoints: usize,
    /// Matches in the best window.
    pub matches: usize,
    /// Verified inliers of the best window.
    pub inliers: usize,
    /// Inlier reprojection RMSE, pixels.
    pub rmse_px: f64,
    /// One-sigma position uncertainty, metres.
    pub position_sigma_m: f64,
    /// One-sigma rotation uncertainty, degrees.
    pub rotation_sigma_deg: f64,
    /// Seconds (detection, all windows).
    pub seconds: f64,
}

impl MatchSummary {
    /// A confidence in `[0, 1]` from the verified inliers (1 from
    /// [`CONFIDENT_INLIERS`] on; 0 when no pose): a ranking score.
    pub fn confidence(&self) -> f64 {
        match self.accepted {
            true => (self.inliers as f64 / CONFIDENT_INLIERS).min(1.0),
            false => 0.0,
        }
    }
}

/// Matches a frame against the windows of `map` around `candidates` (in
/// order, near-duplicates skipped, at most `params.max_candidates`) and
/// keeps the pose with the most inliers. When none gives a pose and
/// `params.sweep` is on, windows over the whole map follow (nearest to the
/// first candidate first; inside the prior's disc when there is one).
/// With `prior`, each window's keypoints are also limited to the prior's
/// disc (plus the view reach). Returns the pose (when one window gave
/// one) and what was done; `None` without candidates.
pub fn match_frame(
    features: &Features,
    intrinsics: &Intrinsics,
    distortion: &BrownDistortion,
    map: &MatchMap,
    candidates: &[[f64; 2]],
    prior: Option<Prior>,
    params: &FineParams,
) -> Result<Option<(Option<Pose>, MatchSummary)>> {
    let t0 = Instant::now();
    let Some(&first) = candidates.first() else {
        return Ok(None);
    };
    let mut locate = params.locate.clone();
    locate.prior = prior;
    let mut tried: Vec<[f64; 2]> = Vec::new();
    let mut best = None;
    let skip = SAME_CANDIDATE * params.window_reach_m;
    type Best = Option<(Option<Pose>, MatchSummary)>;
    let try_window = |xy: [f64; 2], tried: &mut Vec<[f64; 2]>, best: &mut Best| -> Result<bool> {
        if tried
            .iter()
            .any(|t| (t[0] - xy[0]).hypot(t[1] - xy[1]) < skip)
        {
            return Ok(false);
        }
        tried.push(xy);
        let window = MapImage::window(&map.tiles, xy, params.window_reach_m)?;
        if window.features.is_empty() {
            return Ok(false);
        }
        let r = skyloc_match::locate_features(features, intrinsics, distortion, &window, &locate)?;
        let better = match &*best {
            None => true,
            Some((p, s)) => (r.pose.is_some(), r.inliers) > (p.is_some(), s.inliers),
        };
        let done = r.pose.is_some() && r.inliers >= params.stop_inliers;
        if better {
            let summary = MatchSummary {
                accepted: r.pose.is_some(),
                reason: r.failure.as_ref().map(ToString::to_string),
                candidate: tried.len() - 1,
                candidate_xy: xy,
                tried: 0,
                frame_keypoints: r.frame_keypoints,
                map_keypoints: r.map_keypoints,
                matches: r.matches,
                inliers: r.inliers,
                rmse_px: r.rmse_px,
                position_sigma_m: r.position_sigma,
                rotation_sigma_deg: r.rotation_sigma_deg,
                seconds: 0.0,
            };
            *best = Some((r.pose, summary));
        }
        Ok(done)
    };
    let mut stopped = false;
    for &xy in candidates {
        if tried.len() >= params.max_candidates || stopped {
            break;
        }
        stopped = try_window(xy, &mut tried, &mut best)?;
    }
    let found = |b: &Best| b.as_ref().is_some_and(|(p, _)| p.is_some());
    if params.sweep && !stopped && !found(&best) {
        for xy in sweep_centres(map, first, prior, params) {
            if try_window(xy, &mut tried, &mut best)? || found(&best) {
                break;
            }
        }
    }
    let n = tried.len();
    Ok(best.map(|(p, mut s)| {
        s.tried = n;
        s.seconds = t0.elapsed().as_secs_f64();
        (p, s)
    }))
}

/// Window centres over the map's extent (or the prior's disc), spaced by
/// the window reach, nearest to `start` first.
fn sweep_centres(
    map: &MatchMap,
    start: [f64; 2],
    prior: Option<Prior>,
    params: &FineParams,
) -> Vec<[f64; 2]> {
    let step = params.window_reach_m * SWEEP_STEP;
    let Some((mut lo, mut hi)) = map.extent() else {
        return Vec::new();
    };
    if let Some(p) = prior {
        lo = [lo[0].max(p.xy[0] - p.radius), lo[1].max(p.xy[1] - p.radius)];
        hi = [hi[0].min(p.xy[0] + p.radius), hi[1].min(p.xy[1] + p.radius)];
    }
    if !(step > 0.0 && lo[0] <= hi[0] && lo[1] <= hi[1]) {
        return Vec::new();
    }
    let n = |a: f64, b: f64| ((b - a) / step).ceil().max(0.0) as usize + 1;
    let (nx, ny) = (n(lo[0], hi[0]), n(lo[1], hi[1]));
    let mut out: Vec<[f64; 2]> = (0..ny)
        .flat_map(|j| (0..nx).map(move |i| (i, j)))
        .map(|(i, j)| [lo[0] + i as f64 * step, lo[1] + j as f64 * step])
        .collect();
    let d = |c: &[f64; 2]| (c[0] - start[0]).hypot(c[1] - start[1]);
    out.sort_by(|a, b| d(a).total_cmp(&d(b)));
    out.truncate(params.max_sweep_windows);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use skyloc_core::pose::EulerConvention;
    use skyloc_core::raster::GeoTransform;
    use skyloc_match::testing::{render_flat, texture};

    #[test]
    fn the_window_with_the_frame_wins_over_a_retrieved_one_without_it() {
        // A map of two 1 m/px tiles over flat ground; the frame sees the
        // east one.
        let side = 480;
        let mut tiles = Vec::new();
        let mut orthos = Vec::new();
        for (t, seed) in [(0usize, 3u64), (1, 17)] {
            let mut ortho = texture(side, side, seed);
            ortho.geo = Some(GeoTransform::north_up(
                (t * side) as f64,
                side as f64,
                1.0,
                1.0,
            ));
            tiles.push(
                MapImage::new(&ortho, &Elevation::Constant(0.0), &MapParams::default()).unwrap(),
            );
            orthos.push(ortho);
        }
        let map = MatchMap {
            tiles,
            detector: None,
        };
        let k = Intrinsics::new(640, 480, 400.0, 400.0, 320.0, 240.0).unwrap();
        let centre = [720.0, 240.0, 100.0];
        let angles = EulerConvention::YawPitchRoll {
            yaw: 40.0,
            pitch: -90.0,
            roll: 0.0,
        };
        let pose = Pose::from_euler(&angles, centre).unwrap();
        let frame = render_flat(&orthos[1], &pose, &k, 0.0).unwrap();
        let image = Rgb {
            width: frame.width,
            height: frame.height,
            data: frame.data.iter().flat_map(|&v| [v, v, v]).collect(),
        };
        let params = FineParams {
            window_reach_m: 240.0,
            ..FineParams::default()
        };
        let f = map.frame_keypoints(&image, &params).unwrap();
        // The west tile's centre first (a wrong retrieval), then the east.
        let cand = [[240.0, 240.0], [720.0, 240.0]];
        let (p, s) = match_frame(
            &f,
            &k,
            &BrownDistortion::default(),
            &map,
            &cand,
            None,
            &params,
        )
        .unwrap()
        .unwrap();
        assert!(s.accepted, "{s:?}");
        assert_eq!((s.candidate, s.tried), (1, 2));
        assert!(s.confidence() > 0.0);
        let c = p.unwrap().camera_center();
        let err = (0..3)
            .map(|i| (c[i] - centre[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(err < 0.5, "{c:?}");
        // Only the wrong window and no sweep: no pose, a reason, no
        // confidence.
        let no_sweep = FineParams {
            sweep: false,
            ..params.clone()
        };
        let none = BrownDistortion::default();
        let (p, s) = match_frame(&f, &k, &none, &map, &cand[..1], None, &no_sweep)
            .unwrap()
            .unwrap();
        assert!(p.is_none() && !s.accepted && s.reason.is_some(), "{s:?}");
        assert_eq!((s.confidence(), s.tried), (0.0, 1));
        // With the sweep, the map beyond the wrong window is searched.
        let (p, s) = match_frame(&f, &k, &none, &map, &cand[..1], None, &params)
            .unwrap()
            .unwrap();
        assert!(s.accepted && s.tried > 1, "{s:?}");
        let c = p.unwrap().camera_center();
        assert!((c[0] - centre[0]).hypot(c[1] - centre[1]) < 0.5, "{c:?}");
        // A prior's disc around the wrong place keeps the sweep out of the
        // right one.
        let far = Prior {
            xy: [240.0, 240.0],
            radius: 50.0,
        };
        let (p, _) = match_frame(&f, &k, &none, &map, &cand[..1], Some(far), &params)
            .unwrap()
            .unwrap();
        assert!(p.is_none());
        // No candidate: nothing tried.
        assert!(
            match_frame(
                &f,
                &k,
                &BrownDistortion::default(),
                &map,
                &[],
                None,
                &params
            )
            .unwrap()
            .is_none()
        );
    }
}

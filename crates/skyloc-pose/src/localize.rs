//! The coarse-to-fine localisation of one frame:
//!
//! 1. **Enhance** (skyloc-enhance) when the frame is dark: the enhancer's
//!    own luminance gate decides ([`EnhanceMode::Auto`]).
//! 2. **Retrieve** (skyloc-features): the frame's EffiVGG descriptor
//!    against the map's satellite tiles; the top `top_k` tiles.
//! 3. **Views** ([`crate::views`]): with a database of rendered views of
//!    the map, the frame's position is the weighted mode of its most
//!    similar views' camera centres (the same descriptor as step 2).
//! 4. **Regress** (this crate): the camera pose from the pose network. With
//!    views, the network gives the rotation, the views the position;
//!    without views, the regressed position is moved
//!    into the nearest retrieved tile (`snap_to_tile`). With regression
//!    off, the pose is the views' estimate (the rotation of the best view),
//!    or without views the retrieval-only baseline: the best tile's centre
//!    at `retrieval_altitude_m` (default: the mean training altitude of the
//!    pose model), looking straight down, heading north.
//! 5. **Match** ([`crate::fine`], skyloc-match; with a [`MatchMap`] and
//!    the frame's intrinsics): the frame as captured, contrast-stretched,
//!    matched to the ortho's keypoints in windows around the prior's
//!    position, the coarse estimate and the retrieved tiles (then a sweep
//!    over the map), the pose by PnP; the pose with the most inliers
//!    replaces the coarse one. No depth needed: the fine stage of a
//!    camera-only drone.
//! 6. **Refine** (skyloc-icp): the frame's depth back-projected with the
//!    regressed (or matched) pose, registered point-to-plane to the map
//!    cloud, coarse to fine over `icp.max_distances` (after a matched pose
//!    with the prior's small trust region); kept when the final fitness
//!    reaches `icp.min_fitness`.
//!
//! Every step can be switched off. A frame that cannot be localised gets
//! a reason and no pose, never a made-up one: a regressed position outside
//! every tile (by more than `map_margin_m`), ICP asked for without depth,
//! intrinsics or a map cloud.
//!
//! **Confidence** (in `[0, 1]`): for a matched pose, its verified inliers
//! ([`MatchSummary::confidence`]); otherwise the descriptor similarity of
//! the best of the top-`k` tiles that contains the final position (0 when
//! none does: retrieval and regression disagree); times the ICP fitness
//! when ICP ran. A ranking score, not a probability.
//!
//! Frames: the map frame of the dataset (x east, y north, z up, metres);
//! poses world-to-camera.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};
use skyloc_core::camera::{BrownDistortion, Intrinsics};
use skyloc_core::pose::{Pose, Quat, Sim3};
use skyloc_core::raster::Raster;
use skyloc_enhance::Enhancer;
use skyloc_enhance::frame::Frame;
use skyloc_features::retrieve::{RgbImage, preprocess as retrieval_input, top_k};
use skyloc_icp::{IcpParams, Method, Target, register};
use skyloc_nn::infer::Model;
use skyloc_nn::{Normalisation, Tensor};

use crate::data::Rgb;
use crate::data::input_norm;
use crate::fine::{FineParams, MatchMap, MatchSummary, match_frame};
use crate::regress::PoseRegressor;
use crate::views::{ViewEstimate, ViewIndex, ViewParams};
use crate::{Error, Result};

pub use crate::data::NADIR_NORTH_UP;
/// Frames darker than this mean luminance (in [0, 1]) are enhanced by the
/// pipeline: rendered daylight frames are 0.3-0.45, night renderings
/// 0.05-0.15 (the enhancer's own default gate, 0.35, is for stand-alone
/// use on photos).
pub const DEFAULT_LOW_LIGHT_LUMINANCE: f32 = 0.2;
use skyloc_dataset::layout::{SATELLITE_DIR, TILES_JSON};

/// When to enhance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum EnhanceMode {
    /// Never.
    Off,
    /// When the enhancer's luminance gate says the frame is dark.
    Auto,
}

/// ICP refinement settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct IcpRefineParams {
    /// Use every `stride`-th depth pixel in each direction.
    pub stride: usize,
    /// Correspondence distances of the coarse-to-fine passes, metres.
    pub max_distances: Vec<f64>,
    /// Iterations per pass.
    pub iterations: usize,
    /// Smallest final fitness (inlier fraction) to accept the refinement.
    pub min_fitness: f64,
    /// Largest camera-centre correction to accept, metres: ICP on smooth
    /// terrain from a far-off start slides into a wrong minimum with a good
    /// fitness, so a larger jump is rejected (a trust region).
    pub max_correction_m: f64,
    /// Headings tried from an image-based start (1: only the coarse one):
    /// the coarse rotation turned about the vertical through the camera by
    /// `360 / n` degree steps, each refined, the best accepted fitness
    /// kept. The network's viewing direction is close (median 4 degrees on
    /// the held-out flight) but its heading is not (median 31 degrees),
    /// and ICP does not recover a heading that far off. A start from a
    /// prior pose uses only its own heading.
    pub yaw_hypotheses: usize,
    /// Headings that go on past the first (widest) pass: the best by
    /// first-pass fitness, then inlier RMSE (`>= yaw_hypotheses`: all).
    pub heading_survivors: usize,
}

impl IcpRefineParams {
    /// The settings for a start from a prior pose (see
    /// [`LocalizeParams::prior_icp_params`]).
    pub fn for_prior() -> Self {
        Self {
            max_distances: vec![30.0, 10.0, 3.0],
            max_correction_m: 40.0,
            yaw_hypotheses: 1,
            heading_survivors: 1,
            ..Self::default()
        }
    }
}

impl Default for IcpRefineParams {
    fn default() -> Self {
        Self {
            stride: 8,
            max_distances: vec![60.0, 30.0, 10.0, 3.0],
            iterations: 30,
            min_fitness: 0.5,
            max_correction_m: 100.0,
            yaw_hypotheses: 12,
            heading_survivors: 4,
        }
    }
}

/// Pipeline settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LocalizeParams {
    /// Low-light enhancement.
    pub enhance: EnhanceMode,
    /// Retrieval (confidence; the pose itself when regression is off).
    pub retrieval: bool,
    /// The rendered-view database (when the pipeline has one).
    pub views: bool,
    /// Pose regression.
    pub regression: bool,
    /// Coarse to fine: with retrieval and regression both on, the
    /// regressed position is moved into the nearest of the top-`k` tiles
    /// (unchanged when it already lies in one): the regression refines
    /// within the retrieved tile instead of overriding retrieval.
    pub snap_to_tile: bool,
    /// ICP refinement.
    pub icp: bool,
    /// Start from the frame's prior pose (e.g. a degraded GNSS/IMU fix)
    /// instead of retrieval and regression: ICP alone refines it.
    pub coarse_from_prior: bool,
    /// Tiles kept by retrieval.
    pub top_k: usize,
    /// Altitude of the retrieval-only pose, metres (map frame z); `None`:
    /// the pose model's mean training altitude.
    pub retrieval_altitude_m: Option<f64>,
    /// A position farther than this outside every tile is "not localised".
    pub map_margin_m: f64,
    /// ICP settings from an image-based start (retrieval, views,
    /// regression).
    pub icp_params: IcpRefineParams,
    /// ICP settings from a prior pose ([`Self::coarse_from_prior`]): a
    /// prior is metres off, so the passes start at 30 m, the trust region
    /// is 40 m and only its own heading is tried (on the demo flight a
    /// 60 m first pass let one of 40 prior frames slide 49 m away).
    pub prior_icp_params: IcpRefineParams,
    /// The views' estimate.
    pub view_params: ViewParams,
    /// Camera-only fine stage (with a [`MatchMap`] and the frame's
    /// intrinsics): the frame matched to the ortho around the coarse
    /// candidates, the pose by PnP ([`crate::fine`]). When it finds a
    /// pose, that pose replaces the coarse one and ICP (for frames with
    /// depth) refines from it with the prior's small trust region.
    pub matching: bool,
    /// The fine stage's settings.
    pub fine: FineParams,
    /// With the frame's prior pose: the prior's horizontal position is
    /// within this radius of the truth (metres, e.g. dead reckoning since
    /// GNSS was lost). The fine stage then searches the map inside it
    /// (the prior's position, then the retrieved tiles within reach).
    pub prior_radius_m: Option<f64>,
}

impl Default for LocalizeParams {
    fn default() -> Self {
        Self {
            enhance: EnhanceMode::Auto,
            retrieval: true,
            views: true,
            regression: true,
            snap_to_tile: true,
            icp: true,
            coarse_from_prior: false,
            top_k: 10,
            retrieval_altitude_m: None,
            map_margin_m: 100.0,
            icp_params: IcpRefineParams::default(),
            prior_icp_params: IcpRefineParams::for_prior(),
            view_params: ViewParams::default(),
            matching: true,
            fine: FineParams::default(),
            prior_radius_m: None,
        }
    }
}

/// One satellite tile of the map.
#[derive(Debug, Clone, PartialEq)]
pub struct Tile {
    /// File name under `satellite/`.
    pub name: String,
    /// South-west corner (map frame).
    pub min: [f64; 2],
    /// North-east corner.
    pub max: [f64; 2],
}

impl Tile {
    /// Centre of the tile.
    pub fn centre(&self) -> [f64; 2] {
        [
            (self.min[0] + self.max[0]) / 2.0,
            (self.min[1] + self.max[1]) / 2.0,
        ]
    }

    /// Distance from `p` to the tile (0 inside), and the nearest point.
    pub fn nearest(&self, p: [f64; 2]) -> (f64, [f64; 2]) {
        let q = [
            p[0].clamp(self.min[0], self.max[0]),
            p[1].clamp(self.min[1], self.max[1]),
        ];
        (((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt(), q)
    }

    fn contains(&self, p: [f64; 2], margin: f64) -> bool {
        p[0] >= self.min[0] - margin
            && p[0] <= self.max[0] + margin
            && p[1] >= self.min[1] - margin
            && p[1] <= self.max[1] + margin
    }
}

/// The map: tiles with descriptors, and optionally the map cloud.
#[derive(Debug)]
pub struct MapIndex {
    /// The tiles, in `tiles.json` order.
    pub tiles: Vec<Tile>,
    /// Tile descriptors `[tiles, dim]` (L2-normalised).
    pub descriptors: Tensor,
    /// The map cloud prepared for point-to-plane ICP.
    pub cloud: Option<Target>,
}

/// Reads the tiles of a skyloc-dataset folder (`tiles.json`: `name`,
/// `bounds` in the map frame).
pub fn read_tiles(dataset: &Path) -> Result<Vec<Tile>> {
    let path = dataset.join(TILES_JSON);
    let text =
        skyloc_core::fsutil::read_regular_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| Error::input(&path, e.to_string()))?;
    let list = v["tiles"]
        .as_array()
        .ok_or_else(|| Error::input(&path, "no 'tiles' list"))?;
    let mut tiles = Vec::with_capacity(list.len());
    for (i, t) in list.iter().enumerate() {
        let bad = || Error::input(&path, format!("tile {i}: needs 'name' and 'bounds'"));
        let name = t["name"].as_str().ok_or_else(bad)?.to_owned();
        let b = &t["bounds"];
        let f = |a: usize, c: usize| b[a][c].as_f64().ok_or_else(bad);
        tiles.push(Tile {
            name,
            min: [f(0, 0)?, f(0, 1)?],
            max: [f(1, 0)?, f(1, 1)?],
        });
    }
    if tiles.is_empty() {
        return Err(Error::input(&path, "the map has no tiles"));
    }
    Ok(tiles)
}

/// Descriptor of one RGB image with a retrieval model.
fn describe(features: &Model, size: usize, norm: &Normalisation, img: &Rgb) -> Result<Tensor> {
    let x = retrieval_input(
        &RgbImage {
            width: img.width,
            height: img.height,
            data: &img.data,
        },
        size,
        norm,
    )?;
    let mut out = features.run(&[x])?;
    if out.is_empty() {
        return Err(Error::param("features", "the model returned nothing"));
    }
    Ok(out.swap_remove(0))
}

impl MapIndex {
    /// Embeds the tiles of `dataset` with `features` (input side `size`)
    /// and prepares `cloud` (map frame points) for ICP.
    pub fn build(
        dataset: &Path,
        features: &Model,
        size: usize,
        cloud: Option<&[[f64; 3]]>,
    ) -> Result<Self> {
        let tiles = read_tiles(dataset)?;
        let norm = input_norm(features)?;
        let paths: Vec<PathBuf> = tiles
            .iter()
            .map(|t| dataset.join(SATELLITE_DIR).join(&t.name))
            .collect();
        let stack = skyloc_features::data::load_stack(&paths, size, &norm)?;
        let (d, dim) = skyloc_features::embed::embed_stack(features, &stack)?;
        let descriptors = Tensor::new(vec![tiles.len(), dim], d)?;
        let cloud = match cloud {
            Some(p) => Some(Target::new(
                p,
                &IcpParams::new(Method::PointToPlane).target_options(),
            )?),
            None => None,
        };
        Ok(Self {
            tiles,
            descriptors,
            cloud,
        })
    }

    /// Whether `p` lies within `margin` of some tile.
    pub fn covers(&self, p: [f64; 2], margin: f64) -> bool {
        self.tiles.iter().any(|t| t.contains(p, margin))
    }
}

/// A map cloud from DSM GeoTIFFs: one point per `step`-th cell in each
/// direction, at the cell centre (no-data and non-finite cells skipped).
pub fn dsm_cloud(dsm_files: &[PathBuf], step: usize) -> Result<Vec<[f64; 3]>> {
    if step == 0 {
        return Err(Error::param("step", "must be >= 1"));
    }
    let mut pts = Vec::new();
    for f in dsm_files {
        let r: Raster<f32> = skyloc_io::raster::read_f32(f)?;
        let geo = r
            .geo
            .ok_or_else(|| Error::input(f, "the DSM is not georeferenced"))?;
        for row in (0..r.height).step_by(step) {
            for col in (0..r.width).step_by(step) {
                let z = r.data[(row * r.width + col) * r.bands];
                if !z.is_finite() || r.nodata.is_some_and(|n| f64::from(z) == n) {
                    continue;
                }
                let [x, y] = geo.pixel_to_map(col as f64 + 0.5, row as f64 + 0.5);
                pts.push([x, y, f64::from(z)]);
            }
        }
    }
    if pts.is_empty() {
        return Err(Error::param("dsm", "no valid DSM cell"));
    }
    Ok(pts)
}

/// One frame to localise.
#[derive(Debug, Clone)]
pub struct FrameInput {
    /// Frame name (the pose file's key).
    pub name: String,
    /// The image.
    pub image: Rgb,
    /// Depth (z along the optical axis, metres), for ICP.
    pub depth: Option<Raster<f32>>,
    /// Intrinsics of the image (for back-projecting the depth, and for
    /// the matching stage's PnP).
    pub intrinsics: Option<Intrinsics>,
    /// Radial distortion of the image (zero: none).
    pub distortion: BrownDistortion,
    /// A prior pose (used with [`LocalizeParams::coarse_from_prior`]).
    pub prior: Option<Pose>,
}

/// What ICP did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IcpSummary {
    /// Final fitness.
    pub fitness: f64,
    /// Final inlier RMSE, metres.
    pub rmse_m: f64,
    /// Iterations over all passes.
    pub iterations: usize,
    /// Source points.
    pub points: usize,
    /// How far ICP moved the camera centre, metres.
    pub correction_m: f64,
    /// Accepted: ICP made at least one update (it makes none where the
    /// problem is degenerate, e.g. over flat ground, which constrains
    /// neither the position along the ground nor the heading), the fitness
    /// is high enough and the correction small enough.
    pub accepted: bool,
    /// Why the last ICP pass stopped ([`skyloc_icp::StopReason::name`]:
    /// e.g. `degenerate` over flat ground).
    #[serde(default)]
    pub stop: String,
    /// Heading offset of the kept start from the coarse pose, degrees.
    pub yaw_offset_deg: f64,
    /// Starts refined.
    pub hypotheses: usize,
    /// Seconds.
    pub seconds: f64,
}

/// The outcome for one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameResult {
    /// Frame name.
    pub name: String,
    /// The final pose, `None` when not localised.
    pub pose: Option<Pose>,
    /// Why not localised.
    pub reason: Option<String>,
    /// Confidence in `[0, 1]` (see the module docs).
    pub confidence: f64,
    /// The enhancer ran on the frame.
    pub enhanced: bool,
    /// Best tile and its similarity.
    pub tile: Option<(String, f32)>,
    /// The pose before ICP.
    pub coarse: Option<Pose>,
    /// The views' estimate, when it ran.
    pub view: Option<ViewEstimate>,
    /// ICP, when it ran.
    pub icp: Option<IcpSummary>,
    /// The fine matching stage, when it ran.
    pub matched: Option<MatchSummary>,
    /// Milliseconds of enhance + retrieve + regress + match (ICP
    /// excluded).
    pub ms_without_icp: f64,
}

/// The pipeline with its models and map.
#[derive(Debug)]
pub struct Localizer<'a> {
    /// Settings.
    pub params: LocalizeParams,
    /// The pose model (required when regression is on).
    pub regressor: Option<&'a PoseRegressor>,
    /// The retrieval model and its input side.
    pub features: Option<(&'a Model, usize)>,
    /// The enhancer.
    pub enhancer: Option<&'a Enhancer>,
    /// The map.
    pub map: &'a MapIndex,
    /// Rendered views of the map (used when `params.views`).
    pub views: Option<&'a ViewIndex>,
    /// The map's ortho keypoints (used when `params.matching`).
    pub matcher: Option<&'a MatchMap>,
}

impl Localizer<'_> {
    /// Localises one frame.
    pub fn localize(&self, frame: &FrameInput) -> Result<FrameResult> {
        let t0 = Instant::now();
        let mut res = FrameResult {
            name: frame.name.clone(),
            pose: None,
            reason: None,
            confidence: 0.0,
            enhanced: false,
            tile: None,
            coarse: None,
            view: None,
            icp: None,
            matched: None,
            ms_without_icp: 0.0,
        };
        let mut img = frame.image.clone();
        if let (EnhanceMode::Auto, Some(e)) = (self.params.enhance, self.enhancer) {
            let f = Frame::from_u8(img.width, img.height, 3, &img.data)?;
            let (out, rep) = e.enhance(&f)?;
            if !rep.gated {
                res.enhanced = true;
                img.data = out.to_u8();
            }
        }
        let views = self
            .views
            .filter(|_| self.params.views && !self.params.coarse_from_prior);
        let descriptor = if self.params.retrieval || views.is_some() {
            let (m, size) = self
                .features
                .ok_or_else(|| Error::param("retrieval", "no retrieval model"))?;
            Some(describe(m, size, &input_norm(m)?, &img)?)
        } else {
            None
        };
        let mut hits = Vec::new();
        if let (true, Some(d)) = (self.params.retrieval, &descriptor) {
            hits = top_k(d, &self.map.descriptors, self.params.top_k)?
                .into_iter()
                .next()
                .unwrap_or_default();
            res.tile = hits
                .first()
                .map(|h| (self.map.tiles[h.index].name.clone(), h.score));
        }
        if let (Some(v), Some(d)) = (views, &descriptor) {
            res.view = Some(v.estimate(d, &self.params.view_params)?);
        }
        let regressed = match (self.params.regression, self.params.coarse_from_prior) {
            (true, false) => {
                let reg = self
                    .regressor
                    .ok_or_else(|| Error::param("regression", "no pose model"))?;
                let x = reg.input(&img)?;
                reg.run(&[x])?.into_iter().next()
            }
            _ => None,
        };
        let coarse = if self.params.coarse_from_prior {
            if frame.prior.is_none() {
                res.reason = Some("a prior pose was asked for, but the frame has none".into());
                return Ok(res);
            }
            frame.prior
        } else if let Some(v) = &res.view {
            // The views place the frame (their altitude too: closer than
            // the network's on the held-out flight, median 26 m against
            // 30 m); the network, when on, gives the rotation.
            let rotation = regressed.map_or(v.rotation, |p| p.rotation);
            Some(Pose::from_rotation_and_center(rotation, v.center))
        } else if let Some(p) = regressed {
            match self.params.snap_to_tile && !hits.is_empty() {
                true => {
                    let c = p.camera_center();
                    let best = hits
                        .iter()
                        .map(|h| self.map.tiles[h.index].nearest([c[0], c[1]]))
                        .min_by(|a, b| a.0.total_cmp(&b.0));
                    Some(match best {
                        Some((_, q)) => {
                            Pose::from_rotation_and_center(p.rotation, [q[0], q[1], c[2]])
                        }
                        None => p,
                    })
                }
                false => Some(p),
            }
        } else if let Some(h) = hits.first() {
            let c = self.map.tiles[h.index].centre();
            let z = match (self.params.retrieval_altitude_m, self.regressor) {
                (Some(z), _) => z,
                (None, Some(r)) => r.normalisation().mean[2],
                (None, None) => {
                    return Err(Error::param(
                        "retrieval_altitude_m",
                        "needed for the retrieval-only pose without a pose model",
                    ));
                }
            };
            let [w, x, y, zq] = NADIR_NORTH_UP;
            Some(Pose::from_rotation_and_center(
                Quat::new(w, x, y, zq)?,
                [c[0], c[1], z],
            ))
        } else {
            None
        };
        // The frame as captured: skyloc-match stretches its contrast, and
        // on the demo's night frames that matches more than the enhanced
        // frame does (52.5 % within 5 m against 45 %, docs/MATCH.md).
        let matched = self.fine_stage(frame, &frame.image, coarse.as_ref(), &hits)?;
        let coarse = match matched {
            Some((p, summary)) => {
                let pose = p.filter(|_| summary.accepted);
                res.matched = Some(summary);
                pose.or(coarse)
            }
            None => coarse,
        };
        let from_match = res.matched.as_ref().is_some_and(|m| m.accepted);
        res.ms_without_icp = t0.elapsed().as_secs_f64() * 1e3;
        let Some(coarse) = coarse else {
            res.reason = Some("neither retrieval, views nor regression is on".into());
            return Ok(res);
        };
        let c = coarse.camera_center();
        if !self.map.covers([c[0], c[1]], self.params.map_margin_m) {
            res.reason = Some(format!(
                "outside every tile: estimated position ({:.0}, {:.0}) is more than {} m from the map",
                c[0], c[1], self.params.map_margin_m
            ));
            return Ok(res);
        }
        res.coarse = Some(coarse);
        let mut pose = coarse;
        let mut icp_fitness = 1.0;
        if self.params.icp {
            let (Some(depth), Some(k)) = (&frame.depth, &frame.intrinsics) else {
                res.reason = Some("ICP asked for, but the frame has no depth or intrinsics".into());
                return Ok(res);
            };
            let Some(target) = &self.map.cloud else {
                res.reason = Some("ICP asked for, but the map has no cloud".into());
                return Ok(res);
            };
            // From a prior or a matched pose, ICP only refines: small
            // passes, a small trust region, its own heading.
            let ip = match self.params.coarse_from_prior || from_match {
                true => &self.params.prior_icp_params,
                false => &self.params.icp_params,
            };
            let s = refine_headings(&pose, depth, k, target, ip)?;
            if let Some((refined, summary)) = s {
                if summary.accepted {
                    pose = refined;
                    icp_fitness = summary.fitness;
                }
                res.icp = Some(summary);
            }
        }
        let p = pose.camera_center();
        res.confidence = hits
            .iter()
            .find(|h| self.map.tiles[h.index].contains([p[0], p[1]], 0.0))
            .map_or(0.0, |h| f64::from(h.score).clamp(0.0, 1.0))
            * icp_fitness;
        if !self.params.retrieval {
            res.confidence = icp_fitness;
        }
        if let Some(m) = res.matched.as_ref().filter(|m| m.accepted) {
            res.confidence = m.confidence() * icp_fitness;
        }
        res.pose = Some(pose);
        Ok(res)
    }

    /// The fine matching stage, when it is on and can run: the frame's
    /// keypoints against the map windows around the candidates (the
    /// prior's position within its radius; the coarse estimate; the
    /// retrieved tiles, best first).
    fn fine_stage(
        &self,
        frame: &FrameInput,
        img: &Rgb,
        coarse: Option<&Pose>,
        hits: &[skyloc_features::retrieve::Hit],
    ) -> Result<Option<(Option<Pose>, MatchSummary)>> {
        let (true, Some(map), Some(k)) = (self.params.matching, self.matcher, &frame.intrinsics)
        else {
            return Ok(None);
        };
        let prior = match (self.params.prior_radius_m, &frame.prior) {
            (Some(radius), Some(p)) => {
                let c = p.camera_center();
                Some(skyloc_match::Prior {
                    xy: [c[0], c[1]],
                    radius,
                })
            }
            _ => None,
        };
        let mut candidates = Vec::new();
        candidates.extend(prior.map(|p| p.xy));
        if let Some(c) = coarse.map(Pose::camera_center) {
            candidates.push([c[0], c[1]]);
        }
        candidates.extend(hits.iter().map(|h| self.map.tiles[h.index].centre()));
        if let Some(p) = prior {
            // Inside the radius only (a window reaches past its centre).
            let reach = p.radius + self.params.fine.window_reach_m;
            candidates.retain(|c| (c[0] - p.xy[0]).hypot(c[1] - p.xy[1]) <= reach);
        }
        let features = map.frame_keypoints(img, &self.params.fine)?;
        match_frame(
            &features,
            k,
            &frame.distortion,
            map,
            &candidates,
            prior,
            &self.params.fine,
        )
    }
}

/// Back-projects `depth` (every `stride`-th pixel) to the world with
/// `pose`.
pub fn depth_points(
    pose: &Pose,
    depth: &Raster<f32>,
    k: &Intrinsics,
    stride: usize,
) -> Vec<[f64; 3]> {
    let inv = pose.inverse();
    let sx = f64::from(k.width) / depth.width as f64;
    let sy = f64::from(k.height) / depth.height as f64;
    let mut pts = Vec::new();
    for row in (0..depth.height).step_by(stride.max(1)) {
        for col in (0..depth.width).step_by(stride.max(1)) {
            let z = f64::from(depth.data[(row * depth.width + col) * depth.bands]);
            if !(z.is_finite() && z > 0.0) {
                continue;
            }
            let ray = k.unproject([(col as f64 + 0.5) * sx, (row as f64 + 0.5) * sy]);
            let s = z / ray[2];
            pts.push(inv.transform_point([ray[0] * s, ray[1] * s, ray[2] * s]));
        }
    }
    pts
}

/// [`refine`] from `p.yaw_hypotheses` headings (see
/// [`IcpRefineParams::yaw_hypotheses`]): every heading gets the first
/// (widest) pass; the `p.heading_survivors` best of them (highest fitness,
/// then lowest inlier RMSE, then heading order) get the remaining passes;
/// the accepted result with the highest final fitness (then the lowest
/// RMSE) is kept or, when none is accepted, the best survivor's.
pub fn refine_headings(
    pose: &Pose,
    depth: &Raster<f32>,
    k: &Intrinsics,
    target: &Target,
    p: &IcpRefineParams,
) -> Result<Option<(Pose, IcpSummary)>> {
    let n = p.yaw_hypotheses;
    if n == 0 {
        return Err(Error::param("icp.yaw_hypotheses", "must be >= 1"));
    }
    if p.heading_survivors == 0 {
        return Err(Error::param("icp.heading_survivors", "must be >= 1"));
    }
    let Some((&first_distance, rest)) = p.max_distances.split_first() else {
        return Err(Error::param("icp.max_distances", "needs at least one pass"));
    };
    let c = pose.camera_center();
    let wide = IcpRefineParams {
        max_distances: vec![first_distance],
        ..p.clone()
    };
    let narrow = IcpRefineParams {
        max_distances: rest.to_vec(),
        ..p.clone()
    };
    let mut seconds = 0.0;
    let mut first_pass = Vec::with_capacity(n);
    for h in 0..n {
        let yaw = std::f64::consts::TAU * h as f64 / n as f64;
        // Turning the camera by `yaw` about the world z axis: R' = R Rz(-yaw).
        let start = Pose::from_rotation_and_center(
            pose.rotation
                .multiply(&Quat::from_axis_angle([0.0, 0.0, -yaw])?),
            c,
        );
        let Some((moved, summary)) = refine(&start, depth, k, target, &wide)? else {
            return Ok(None);
        };
        seconds += summary.seconds;
        first_pass.push((yaw, start, moved, summary));
    }
    let ranks = |a: &IcpSummary, b: &IcpSummary| {
        b.fitness
            .total_cmp(&a.fitness)
            .then(a.rmse_m.total_cmp(&b.rmse_m))
    };
    // Stable sort: equal ranks stay in heading order.
    first_pass.sort_by(|a, b| ranks(&a.3, &b.3));
    let mut best: Option<(Pose, IcpSummary)> = None;
    let mut fallback = None;
    for (yaw, start, moved, s1) in first_pass.into_iter().take(p.heading_survivors) {
        let (refined, mut summary) = if rest.is_empty() {
            (moved, s1)
        } else {
            let Some((refined, s2)) = refine(&moved, depth, k, target, &narrow)? else {
                return Ok(None);
            };
            seconds += s2.seconds;
            let correction = skyloc_metrics::pose::position_error(&start, &refined);
            let iterations = s1.iterations + s2.iterations;
            let summary = IcpSummary {
                iterations,
                correction_m: correction,
                accepted: iterations > 0
                    && s2.fitness >= p.min_fitness
                    && correction <= p.max_correction_m,
                ..s2
            };
            (refined, summary)
        };
        summary.yaw_offset_deg = yaw.to_degrees();
        summary.hypotheses = n;
        let better = summary.accepted
            && best
                .as_ref()
                .is_none_or(|(_, b)| ranks(&summary, b) == std::cmp::Ordering::Less);
        if better {
            best = Some((refined, summary.clone()));
        }
        if fallback.is_none() {
            fallback = Some((refined, summary));
        }
    }
    Ok(best.or(fallback).map(|(pose, mut s)| {
        s.seconds = seconds;
        (pose, s)
    }))
}

/// Point-to-plane ICP of the frame's depth points against the map cloud,
/// coarse to fine. `None` when the frame has too few depth points.
pub fn refine(
    pose: &Pose,
    depth: &Raster<f32>,
    k: &Intrinsics,
    target: &Target,
    p: &IcpRefineParams,
) -> Result<Option<(Pose, IcpSummary)>> {
    let t0 = Instant::now();
    let src = depth_points(pose, depth, k, p.stride);
    if src.len() < 3 {
        return Ok(None);
    }
    let mut current: Option<Sim3> = None;
    let mut iterations = 0;
    let mut last = None;
    for &d in &p.max_distances {
        let mut ip = IcpParams::new(Method::PointToPlane);
        ip.max_correspondence_distance = d;
        ip.max_iterations = p.iterations;
        let r = register(&src, target, &ip, current.as_ref())?;
        iterations += r.iterations;
        current = Some(r.transform);
        last = Some(r);
    }
    let (Some(t), Some(r)) = (current, last) else {
        return Ok(None);
    };
    let refined = t.transform_pose(pose);
    let correction = skyloc_metrics::pose::position_error(pose, &refined);
    let summary = IcpSummary {
        fitness: r.fitness,
        rmse_m: r.inlier_rmse,
        iterations,
        points: src.len(),
        correction_m: correction,
        accepted: iterations > 0 && r.fitness >= p.min_fitness && correction <= p.max_correction_m,
        stop: r.stop_reason.name().to_owned(),
        yaw_offset_deg: 0.0,
        hypotheses: 1,
        seconds: t0.elapsed().as_secs_f64(),
    };
    Ok(Some((refined, summary)))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A wavy terrain as a grid of points.
    fn terrain(step: f64) -> Vec<[f64; 3]> {
        let mut v = Vec::new();
        let n = (400.0 / step) as i32;
        for i in -n..=n {
            for j in -n..=n {
                let (x, y) = (f64::from(i) * step, f64::from(j) * step);
                v.push([x, y, 8.0 * (x / 40.0).sin() * (y / 55.0).cos() + 0.02 * x]);
            }
        }
        v
    }

    /// The depth image of the terrain seen from `pose` (ray marching).
    fn render_depth(pose: &Pose, k: &Intrinsics) -> Raster<f32> {
        let h = |x: f64, y: f64| 8.0 * (x / 40.0).sin() * (y / 55.0).cos() + 0.02 * x;
        let inv = pose.inverse();
        let c = pose.camera_center();
        let (w, hh) = (k.width as usize, k.height as usize);
        let mut data = vec![f32::NAN; w * hh];
        for row in 0..hh {
            for col in 0..w {
                let ray = k.unproject([col as f64 + 0.5, row as f64 + 0.5]);
                let dw = inv.transform_vector(ray);
                let mut s = 0.0;
                while s < 1000.0 {
                    let p = [c[0] + dw[0] * s, c[1] + dw[1] * s, c[2] + dw[2] * s];
                    if p[2] <= h(p[0], p[1]) {
                        data[row * w + col] = (s * ray[2]) as f32;
                        break;
                    }
                    s += 0.25;
                }
            }
        }
        Raster::new(w, hh, 1, data).unwrap()
    }

    #[test]
    fn icp_refinement_pulls_a_perturbed_pose_back() {
        let k = Intrinsics::from_fov(64, 48, 60.0).unwrap();
        let [w, x, y, z] = NADIR_NORTH_UP;
        let nadir = Quat::new(w, x, y, z).unwrap();
        let tilt = Quat::from_axis_angle([0.05, -0.03, 0.4]).unwrap();
        let truth = Pose::from_rotation_and_center(tilt.multiply(&nadir), [10.0, -20.0, 120.0]);
        let depth = render_depth(&truth, &k);
        let off = Pose::from_rotation_and_center(
            Quat::from_axis_angle([0.02, 0.0, 0.03])
                .unwrap()
                .multiply(&truth.rotation),
            [14.0, -17.0, 126.0],
        );
        let target = Target::new(
            &terrain(2.0),
            &IcpParams::new(Method::PointToPlane).target_options(),
        )
        .unwrap();
        let p = IcpRefineParams {
            stride: 2,
            ..IcpRefineParams::default()
        };
        let (refined, s) = refine(&off, &depth, &k, &target, &p).unwrap().unwrap();
        let e = |a: &Pose| skyloc_metrics::pose::position_error(&truth, a);
        assert!(s.accepted, "{s:?}");
        assert!(
            e(&refined) < 0.5 * e(&off),
            "{} -> {}",
            e(&off),
            e(&refined)
        );
        assert!(
            skyloc_metrics::pose::rotation_error_deg(&truth, &refined)
                < skyloc_metrics::pose::rotation_error_deg(&truth, &off)
        );
    }

    #[test]
    fn flat_ground_is_degenerate_and_not_accepted() {
        // A nadir camera 120 m over a plane: the depth constrains height,
        // roll and pitch, not the position along the plane or the heading.
        let k = Intrinsics::from_fov(64, 48, 60.0).unwrap();
        let [w, x, y, z] = NADIR_NORTH_UP;
        let nadir = Quat::new(w, x, y, z).unwrap();
        let start = Pose::from_rotation_and_center(nadir, [14.0, -17.0, 120.0]);
        let depth = Raster::new(64, 48, 1, vec![120.0f32; 64 * 48]).unwrap();
        let mut plane = Vec::new();
        for i in -200..=200 {
            for j in -200..=200 {
                plane.push([f64::from(i) * 2.0, f64::from(j) * 2.0, 0.0]);
            }
        }
        let target = Target::new(
            &plane,
            &IcpParams::new(Method::PointToPlane).target_options(),
        )
        .unwrap();
        let p = IcpRefineParams {
            stride: 2,
            ..IcpRefineParams::default()
        };
        let (_, s) = refine(&start, &depth, &k, &target, &p).unwrap().unwrap();
        assert!(
            s.iterations == 0 && !s.accepted && s.stop == "degenerate",
            "{s:?}"
        );
        let p = IcpRefineParams {
            yaw_hypotheses: 4,
            heading_survivors: 2,
            ..p
        };
        let (_, s) = refine_headings(&start, &depth, &k, &target, &p)
            .unwrap()
            .unwrap();
        assert!(s.iterations == 0 && !s.accepted, "{s:?}");
    }

    #[test]
    fn heading_hypotheses_recover_a_start_turned_around() {
        let k = Intrinsics::from_fov(64, 48, 60.0).unwrap();
        let [w, x, y, z] = NADIR_NORTH_UP;
        let nadir = Quat::new(w, x, y, z).unwrap();
        let truth = Pose::from_rotation_and_center(
            Quat::from_axis_angle([0.03, -0.02, 0.3])
                .unwrap()
                .multiply(&nadir),
            [5.0, -10.0, 120.0],
        );
        let depth = render_depth(&truth, &k);
        let target = Target::new(
            &terrain(2.0),
            &IcpParams::new(Method::PointToPlane).target_options(),
        )
        .unwrap();
        // The start: the true position, heading turned by 180 degrees
        // (R_start = R_true Rz(-180 deg)).
        let turn = std::f64::consts::PI;
        let start = Pose::from_rotation_and_center(
            truth
                .rotation
                .multiply(&Quat::from_axis_angle([0.0, 0.0, -turn]).unwrap()),
            truth.camera_center(),
        );
        let p = |n| IcpRefineParams {
            stride: 2,
            yaw_hypotheses: n,
            ..IcpRefineParams::default()
        };
        let rot = |a: &Pose| skyloc_metrics::pose::rotation_error_deg(&truth, a);
        assert!(rot(&start) > 170.0, "{}", rot(&start));
        let (_, s1) = refine_headings(&start, &depth, &k, &target, &p(1))
            .unwrap()
            .unwrap();
        assert_eq!((s1.hypotheses, s1.yaw_offset_deg), (1, 0.0));
        let (four, s4) = refine_headings(&start, &depth, &k, &target, &p(4))
            .unwrap()
            .unwrap();
        assert!(s4.accepted, "{s4:?}");
        assert_eq!(s4.hypotheses, 4);
        assert!(rot(&four) < 1.0, "{}", rot(&four));
        // The kept start is the best of a superset of the single one.
        assert!(s4.fitness >= s1.fitness || !s1.accepted, "{s4:?} {s1:?}");
        assert_eq!(s4.yaw_offset_deg % 90.0, 0.0);
        assert!(refine_headings(&start, &depth, &k, &target, &p(0)).is_err());
        // One survivor of the first pass: still one of the four headings,
        // refined to the truth.
        let one = IcpRefineParams {
            heading_survivors: 1,
            ..p(4)
        };
        let (kept, s) = refine_headings(&start, &depth, &k, &target, &one)
            .unwrap()
            .unwrap();
        assert!(s.accepted && rot(&kept) < 1.0, "{s:?}");
        let none = IcpRefineParams {
            heading_survivors: 0,
            ..p(4)
        };
        assert!(refine_headings(&start, &depth, &k, &target, &none).is_err());
    }

    #[test]
    fn depth_points_land_on_the_surface() {
        let k = Intrinsics::from_fov(32, 24, 60.0).unwrap();
        let [w, x, y, z] = NADIR_NORTH_UP;
        let pose =
            Pose::from_rotation_and_center(Quat::new(w, x, y, z).unwrap(), [0.0, 0.0, 100.0]);
        // Flat ground at z = 0: depth 100 everywhere for a nadir camera.
        let depth = Raster::new(32, 24, 1, vec![100.0f32; 32 * 24]).unwrap();
        let pts = depth_points(&pose, &depth, &k, 4);
        assert_eq!(pts.len(), 8 * 6);
        assert!(pts.iter().all(|p| p[2].abs() < 1e-9));
        // Image column increases to the east, rows to the south.
        assert!(pts[1][0] > pts[0][0] && pts[8][1] < pts[0][1]);
    }

    #[test]
    fn frames_that_cannot_be_localised_get_a_reason_and_no_pose() {
        let opts = skyloc_nn::infer::InferOptions::default();
        let reg = crate::builtin::regressor(&opts).unwrap();
        let features = skyloc_features::builtin::model(&opts).unwrap();
        let size = skyloc_features::builtin::input_size().unwrap();
        let far = Tile {
            name: "far.png".into(),
            min: [1.0e6, 1.0e6],
            max: [1.0e6 + 100.0, 1.0e6 + 100.0],
        };
        let dim = 256;
        let mut d = vec![0.0f32; dim];
        d[0] = 1.0;
        let map = MapIndex {
            tiles: vec![far.clone()],
            descriptors: Tensor::new(vec![1, dim], d).unwrap(),
            cloud: None,
        };
        let frame = FrameInput {
            name: "f".into(),
            image: Rgb {
                width: 128,
                height: 96,
                data: (0..128 * 96 * 3).map(|i| (i * 13 % 255) as u8).collect(),
            },
            depth: None,
            intrinsics: None,
            distortion: Default::default(),
            prior: None,
        };
        let run = |params: LocalizeParams| {
            Localizer {
                params,
                regressor: Some(&reg),
                features: Some((&features, size)),
                enhancer: None,
                map: &map,
                views: None,
                matcher: None,
            }
            .localize(&frame)
            .unwrap()
        };
        // Regression alone lands far from the only tile.
        let r = run(LocalizeParams {
            retrieval: false,
            icp: false,
            ..LocalizeParams::default()
        });
        assert!(r.pose.is_none());
        assert!(
            r.reason
                .as_deref()
                .unwrap_or("")
                .contains("outside every tile"),
            "{r:?}"
        );
        // Snapped into the retrieved tile it is on the map; ICP then needs depth.
        let r = run(LocalizeParams::default());
        assert!(r.pose.is_none());
        assert!(
            r.reason.as_deref().unwrap_or("").contains("no depth"),
            "{r:?}"
        );
        let c = r.coarse.unwrap().camera_center();
        assert!(far.nearest([c[0], c[1]]).0 < 1e-9);
        // The retrieval-only pose sits at the tile centre, looking down.
        let r = run(LocalizeParams {
            regression: false,
            icp: false,
            retrieval_altitude_m: Some(250.0),
            ..LocalizeParams::default()
        });
        let p = r.pose.unwrap();
        let c = p.camera_center();
        assert!((c[0] - far.centre()[0]).abs() < 1e-6 && (c[2] - 250.0).abs() < 1e-6);
        assert!((p.viewing_direction()[2] + 1.0).abs() < 1e-9);
        assert!(r.confidence > 0.0);
        // A depth frame against a map without a cloud.
        let mut with_depth = frame.clone();
        with_depth.depth = Some(Raster::new(4, 3, 1, vec![100.0f32; 12]).unwrap());
        with_depth.intrinsics = Some(Intrinsics::from_fov(128, 96, 60.0).unwrap());
        let r = Localizer {
            params: LocalizeParams::default(),
            regressor: Some(&reg),
            features: Some((&features, size)),
            enhancer: None,
            map: &map,
            views: None,
            matcher: None,
        }
        .localize(&with_depth)
        .unwrap();
        assert!(
            r.reason.as_deref().unwrap_or("").contains("no cloud"),
            "{r:?}"
        );
    }

    #[test]
    fn tiles_read_and_bad_maps_are_named() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join(TILES_JSON),
            r#"{"tiles": [{"name": "a.png", "bounds": [[0, 0], [10, 20]]}]}"#,
        )
        .unwrap();
        let t = read_tiles(dir.path()).unwrap();
        assert_eq!(t[0].centre(), [5.0, 10.0]);
        std::fs::write(dir.path().join(TILES_JSON), r#"{"tiles": [{"name": 3}]}"#).unwrap();
        let e = read_tiles(dir.path()).unwrap_err().to_string();
        assert!(e.contains("tiles.json") && e.contains("tile 0"), "{e}");
    }
}

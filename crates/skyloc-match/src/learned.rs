//! A learned keypoint detector and descriptor (e.g. a user's SuperPoint
//! export) as an ONNX file, run by skyloc-nn (tract by default, ONNX
//! Runtime optionally), behind the same [`Detector`] trait as SIFT.
//!
//! ## The contract (`skyloc.contract` in the ONNX metadata)
//!
//! * `task`: `"keypoints"`.
//! * one input `image`: `[1, 1, H, W]` f32 grey in [0, 1] (its
//!   normalisation is applied), `H` and `W` dynamic multiples of `m` (the
//!   contract's `multiple_of`; the frame is padded with zeros to them and
//!   the padding masked out);
//! * outputs, in this order: `scores` `[1, 1, H / s, W / s]`, a keypoint
//!   score per cell (higher is better; SuperPoint's full-resolution
//!   heatmap has `s = 1`), and `descriptors` `[1, D, H / d, W / d]`, a
//!   dense descriptor map (SuperPoint: `D = 256`, `d = 8`);
//! * `extra`: `{"score_stride": s, "descriptor_stride": d,
//!   "descriptor_dim": D}`.
//!
//! Keypoints are the score map's local maxima within `nms_radius` cells
//! scoring at least `min_score`, away from the border and the mask, the
//! `max_keypoints` best (ties by position, so the set is deterministic),
//! at the cell centre in image pixels. Each descriptor is the descriptor
//! map sampled bilinearly at the keypoint (half-pixel centres) and scaled
//! to unit length, so the matcher's ratio and mutual tests apply as they
//! do to RootSIFT. Keypoints have no scale or orientation (`scale == 0`):
//! the rotation / scale vote is skipped, and the network itself must cope
//! with the rotation and scale between frame and map.

use std::path::Path;

use crate::detector::Detector;
use crate::gray::Gray;
use crate::sift::{Features, Keypoint};
use crate::{Error, Result};
use skyloc_nn::{
    Dim, Graph, GraphBuilder, InferOptions, Model, ModelContract, Normalisation, Tensor, TensorSpec,
};

/// The contract's `task` of a keypoint network.
pub const KEYPOINT_TASK: &str = "keypoints";
/// Name of the score output.
pub const SCORES_OUTPUT: &str = "scores";
/// Name of the descriptor output.
pub const DESCRIPTORS_OUTPUT: &str = "descriptors";
/// Length below which a descriptor is left unnormalised (all zero).
const MIN_DESCRIPTOR_NORM: f32 = 1e-12;

/// Settings of [`LearnedDetector`].
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LearnedParams {
    /// Most keypoints kept (the best scores).
    pub max_keypoints: usize,
    /// Non-maximum suppression radius, score-map cells.
    pub nms_radius: usize,
    /// Lowest score kept.
    pub min_score: f32,
    /// Keypoints closer than this to the image border are dropped, pixels.
    pub border_px: usize,
}

impl Default for LearnedParams {
    fn default() -> Self {
        Self {
            max_keypoints: 4000,
            nms_radius: 4,
            min_score: 0.005,
            border_px: 4,
        }
    }
}

/// The strides and sizes a keypoint contract declares.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Layout {
    multiple: usize,
    score_stride: usize,
    descriptor_stride: usize,
    dim: usize,
}

/// Checks a contract against the module's keypoint contract.
fn layout(c: &ModelContract, name: &str) -> Result<Layout> {
    let bad = |why: String| Error::input(format!("{name}: not a keypoint model: {why}"));
    if c.task != KEYPOINT_TASK {
        return Err(bad(format!(
            "task is {:?}, expected {KEYPOINT_TASK:?}",
            c.task
        )));
    }
    let [input] = c.inputs.as_slice() else {
        return Err(bad(format!(
            "{} inputs, expected one image",
            c.inputs.len()
        )));
    };
    let multiple = match input.shape.as_slice() {
        [
            Dim::Fixed(1) | Dim::Dynamic { .. },
            Dim::Fixed(1),
            Dim::Dynamic { multiple_of: a, .. },
            Dim::Dynamic { multiple_of: b, .. },
        ] => (*a).max(*b).max(1),
        other => return Err(bad(format!("input shape {other:?}, expected [1, 1, H, W]"))),
    };
    let names: Vec<&str> = c.outputs.iter().map(|o| o.name.as_str()).collect();
    if names != [SCORES_OUTPUT, DESCRIPTORS_OUTPUT] {
        return Err(bad(format!(
            "outputs {names:?}, expected [{SCORES_OUTPUT:?}, {DESCRIPTORS_OUTPUT:?}]"
        )));
    }
    let field = |k: &str| -> Result<usize> {
        c.extra
            .get(k)
            .and_then(|v| v.as_u64())
            .filter(|&v| v > 0)
            .map(|v| v as usize)
            .ok_or_else(|| bad(format!("extra.{k} is missing or not a positive integer")))
    };
    let l = Layout {
        multiple,
        score_stride: field("score_stride")?,
        descriptor_stride: field("descriptor_stride")?,
        dim: field("descriptor_dim")?,
    };
    if multiple % l.score_stride != 0 || multiple % l.descriptor_stride != 0 {
        return Err(bad(format!(
            "multiple_of {multiple} is not a multiple of the strides {} and {}",
            l.score_stride, l.descriptor_stride
        )));
    }
    Ok(l)
}

/// A keypoint network loaded from ONNX, usable wherever SIFT is.
#[derive(Debug)]
pub struct LearnedDetector {
    model: Model,
    layout: Layout,
    params: LearnedParams,
    label: String,
}

impl LearnedDetector {
    /// Loads the model at `path` and checks its contract.
    pub fn load(path: &Path, opts: &InferOptions, params: LearnedParams) -> Result<Self> {
        let bytes = skyloc_core::fsutil::read_file(path)?;
        let label = format!("learned:{}", blake3::hash(&bytes).to_hex());
        let model = Model::from_bytes(&bytes, &path.display().to_string(), opts)?;
        Self::from_model(model, params, label)
    }

    /// A detector from a model already loaded; `label` names it in run
    /// keys (e.g. a digest of its bytes).
    pub fn from_model(model: Model, params: LearnedParams, label: String) -> Result<Self> {
        let layout = layout(model.contract(), model.name())?;
        if params.max_keypoints == 0 || !params.min_score.is_finite() {
            return Err(Error::input(format!(
                "learned detector parameters out of range: {params:?}"
            )));
        }
        Ok(Self {
            model,
            layout,
            params,
            label,
        })
    }

    /// Descriptor length of the model.
    pub fn descriptor_dim(&self) -> usize {
        self.layout.dim
    }
}

impl Detector for LearnedDetector {
    fn detect(&self, image: &Gray, mask: Option<&[bool]>) -> Result<Features> {
        let (w, h) = (image.width, image.height);
        if mask.is_some_and(|m| m.len() != w * h) {
            return Err(Error::input("the mask does not match the image size"));
        }
        let l = self.layout;
        let (pw, ph) = (
            w.div_ceil(l.multiple) * l.multiple,
            h.div_ceil(l.multiple) * l.multiple,
        );
        if pw == 0 || ph == 0 {
            return Ok(Features::default());
        }
        let mut data = vec![0.0f32; pw * ph];
        for y in 0..h {
            data[y * pw..y * pw + w].copy_from_slice(&image.data[y * w..(y + 1) * w]);
        }
        let input = Tensor::new(vec![1, 1, ph, pw], data)?;
        let out = self.model.run(&[input])?;
        let [scores, desc] = out.as_slice() else {
            return Err(Error::input(format!(
                "{}: {} outputs, expected scores and descriptors",
                self.model.name(),
                out.len()
            )));
        };
        let (sw, sh) = (pw / l.score_stride, ph / l.score_stride);
        let (dw, dh) = (pw / l.descriptor_stride, ph / l.descriptor_stride);
        if scores.shape != [1, 1, sh, sw] || desc.shape != [1, l.dim, dh, dw] {
            return Err(Error::input(format!(
                "{}: output shapes {:?} and {:?}, the contract gives [1, 1, {sh}, {sw}] and [1, {}, {dh}, {dw}]",
                self.model.name(),
                scores.shape,
                desc.shape,
                l.dim
            )));
        }
        let s = &scores.data;
        let r = self.params.nms_radius as isize;
        let stride = l.score_stride as f32;
        let allowed = |px: f32, py: f32| {
            let b = self.params.border_px as f32;
            if px < b || py < b || px > w as f32 - 1.0 - b || py > h as f32 - 1.0 - b {
                return false;
            }
            mask.is_none_or(|m| m[py.round() as usize * w + px.round() as usize])
        };
        let mut cand: Vec<(f32, usize)> = Vec::new();
        for cy in 0..sh {
            for cx in 0..sw {
                let v = s[cy * sw + cx];
                if !(v >= self.params.min_score) {
                    continue;
                }
                let mut peak = true;
                'nms: for dy in -r..=r {
                    for dx in -r..=r {
                        let (x, y) = (cx as isize + dx, cy as isize + dy);
                        if (dx, dy) == (0, 0)
                            || x < 0
                            || y < 0
                            || x >= sw as isize
                            || y >= sh as isize
                        {
                            continue;
                        }
                        let o = s[y as usize * sw + x as usize];
                        // Equal scores: the first in raster order wins.
                        let earlier = (y as usize, x as usize) < (cy, cx);
                        if o > v || (o == v && earlier) {
                            peak = false;
                            break 'nms;
                        }
                    }
                }
                let (px, py) = (
                    (cx as f32 + 0.5) * stride - 0.5,
                    (cy as f32 + 0.5) * stride - 0.5,
                );
                if peak && allowed(px, py) {
                    cand.push((v, cy * sw + cx));
                }
            }
        }
        cand.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        cand.truncate(self.params.max_keypoints);
        cand.sort_by_key(|c| c.1);
        let mut f = Features::default();
        let ds = l.descriptor_stride as f32;
        let plane = dw * dh;
        for (v, idx) in cand {
            let (cx, cy) = (idx % sw, idx / sw);
            let (px, py) = (
                (cx as f32 + 0.5) * stride - 0.5,
                (cy as f32 + 0.5) * stride - 0.5,
            );
            // Bilinear sample of the descriptor map (half-pixel centres,
            // edge-clamped).
            let u = ((px + 0.5) / ds - 0.5).clamp(0.0, (dw - 1) as f32);
            let t = ((py + 0.5) / ds - 0.5).clamp(0.0, (dh - 1) as f32);
            let (x0, y0) = (u.floor() as usize, t.floor() as usize);
            let (x1, y1) = ((x0 + 1).min(dw - 1), (y0 + 1).min(dh - 1));
            let (fx, fy) = (u - x0 as f32, t - y0 as f32);
            let mut d: Vec<f32> = (0..l.dim)
                .map(|c| {
                    let m = &desc.data[c * plane..(c + 1) * plane];
                    let top = m[y0 * dw + x0] * (1.0 - fx) + m[y0 * dw + x1] * fx;
                    let bot = m[y1 * dw + x0] * (1.0 - fx) + m[y1 * dw + x1] * fx;
                    top * (1.0 - fy) + bot * fy
                })
                .collect();
            let n = d.iter().map(|x| x * x).sum::<f32>().sqrt();
            if n > MIN_DESCRIPTOR_NORM {
                d.iter_mut().for_each(|x| *x /= n);
            }
            f.keypoints.push(Keypoint {
                x: px,
                y: py,
                scale: 0.0,
                angle: 0.0,
                response: v,
            });
            f.descriptors.extend(d);
        }
        Ok(f)
    }

    fn label(&self) -> String {
        self.label.clone()
    }
}

// ---------------------------------------------------------------------------
// The reference network of the contract
// ---------------------------------------------------------------------------

/// Architecture name of [`reference_graph`].
pub const REFERENCE_ARCHITECTURE: &str = "harris-hog-v1";
/// Input sizes of the reference network must be multiples of this.
const REFERENCE_MULTIPLE: usize = 8;
/// Orientation channels of the reference descriptor.
const REFERENCE_ORIENTATIONS: usize = 8;
/// Pixels per side of a reference descriptor cell.
const REFERENCE_CELL: usize = 4;
/// Cells per side of a reference descriptor (3 x 3, 12 px).
const REFERENCE_CELLS: usize = 3;
/// Harris' trace weight `k`.
const HARRIS_K: f32 = 0.04;
/// Gain that brings the Harris response of [0, 1] images near 1 at a
/// strong corner (the default `min_score` then keeps real corners).
const HARRIS_GAIN: f32 = 1.0e4;
/// Sigma of the structure tensor's Gaussian window, pixels (5 x 5 taps).
const HARRIS_WINDOW_SIGMA: f32 = 1.0;

/// The contract of a keypoint network: grey `[N, 1, H, W]` with `H`, `W`
/// multiples of `multiple`, scores at `score_stride`, `dim`-long
/// descriptors at `descriptor_stride`.
pub fn keypoint_contract(
    architecture: &str,
    multiple: usize,
    score_stride: usize,
    descriptor_stride: usize,
    dim: usize,
) -> ModelContract {
    let dynamic = |name: &str, multiple_of: usize| Dim::Dynamic {
        name: name.into(),
        multiple_of,
    };
    ModelContract {
        version: skyloc_nn::contract::CONTRACT_VERSION,
        task: KEYPOINT_TASK.into(),
        architecture: architecture.into(),
        inputs: vec![TensorSpec {
            name: "image".into(),
            shape: vec![
                Dim::Fixed(1),
                Dim::Fixed(1),
                dynamic("H", multiple),
                dynamic("W", multiple),
            ],
            normalisation: Some(Normalisation::unit(1)),
            description: "grey image in [0, 1], NCHW".into(),
        }],
        outputs: vec![
            TensorSpec {
                name: SCORES_OUTPUT.into(),
                shape: vec![
                    Dim::Fixed(1),
                    Dim::Fixed(1),
                    dynamic("Hs", 1),
                    dynamic("Ws", 1),
                ],
                normalisation: None,
                description: format!("keypoint score per {score_stride} x {score_stride} cell"),
            },
            TensorSpec {
                name: DESCRIPTORS_OUTPUT.into(),
                shape: vec![
                    Dim::Fixed(1),
                    Dim::Fixed(dim),
                    dynamic("Hd", 1),
                    dynamic("Wd", 1),
                ],
                normalisation: None,
                description: format!(
                    "dense {dim}-long descriptors per {descriptor_stride} x {descriptor_stride} cell"
                ),
            },
        ],
        extra: serde_json::json!({
            "score_stride": score_stride,
            "descriptor_stride": descriptor_stride,
            "descriptor_dim": dim,
        }),
    }
}

/// A small keypoint network of the contract, built by hand (no learned
/// weights, no downloads): Harris corners as the score (Sobel gradients,
/// a 5 x 5 Gaussian structure tensor, `det - k trace²`, full resolution)
/// and a HOG-like descriptor (gradient energy in 8 orientations pooled in
/// 4 x 4-pixel cells, 3 x 3 cells every 8 pixels: 72 values, centred 2 px
/// up-left of the cell centre on frame and map alike). Neither rotation
/// nor scale invariant: it tests the plug-in path and serves maps seen at
/// the frame's heading and scale; a real network (a SuperPoint export)
/// goes through the same contract.
pub fn reference_graph() -> Result<Graph> {
    let dim = REFERENCE_ORIENTATIONS * REFERENCE_CELLS * REFERENCE_CELLS;
    let contract = keypoint_contract(
        REFERENCE_ARCHITECTURE,
        REFERENCE_MULTIPLE,
        1,
        REFERENCE_MULTIPLE,
        dim,
    );
    let mut b = GraphBuilder::new(REFERENCE_ARCHITECTURE, 0, contract);
    let x = b.input("image", 1);
    let set = |b: &mut GraphBuilder, name: &str, values: Vec<f32>| -> Result<()> {
        let t = b
            .param_mut(name)
            .ok_or_else(|| Error::input(format!("reference network: no parameter {name}")))?;
        if t.data.len() != values.len() {
            return Err(Error::input(format!(
                "reference network: {name} has {} values, {} given",
                t.data.len(),
                values.len()
            )));
        }
        t.data = values;
        Ok(())
    };
    // Sobel gradients (divided by 8: a unit step gives 1).
    let gx = b.conv("gx", &x, 1, 3, 1, 1, false);
    set(
        &mut b,
        "gx.weight",
        [-1.0, 0.0, 1.0, -2.0, 0.0, 2.0, -1.0, 0.0, 1.0]
            .map(|v| v / 8.0)
            .to_vec(),
    )?;
    let gy = b.conv("gy", &x, 1, 3, 1, 1, false);
    set(
        &mut b,
        "gy.weight",
        [-1.0, -2.0, -1.0, 0.0, 0.0, 0.0, 1.0, 2.0, 1.0]
            .map(|v| v / 8.0)
            .to_vec(),
    )?;
    // Structure tensor, Gaussian-weighted.
    let gauss: Vec<f32> = {
        let g: Vec<f32> = (-2..=2)
            .map(|i: i32| {
                (-(i * i) as f32 / (2.0 * HARRIS_WINDOW_SIGMA * HARRIS_WINDOW_SIGMA)).exp()
            })
            .collect();
        let s: f32 = g.iter().sum();
        let mut k = Vec::with_capacity(25);
        for a in &g {
            for c in &g {
                k.push(a * c / (s * s));
            }
        }
        k
    };
    let xx = b.mul("gxx", &gx, &gx);
    let yy = b.mul("gyy", &gy, &gy);
    let xy = b.mul("gxy", &gx, &gy);
    let window = |b: &mut GraphBuilder, name: &str, v| -> Result<skyloc_nn::Value> {
        let w = b.conv(name, v, 1, 5, 1, 1, false);
        set(b, &format!("{name}.weight"), gauss.clone())?;
        Ok(w)
    };
    let a = window(&mut b, "sxx", &xx)?;
    let c = window(&mut b, "syy", &yy)?;
    let bxy = window(&mut b, "sxy", &xy)?;
    let ac = b.mul("ac", &a, &c);
    let bb = b.mul("bb", &bxy, &bxy);
    let tr = b.add("trace", &a, &c);
    let tr2 = b.mul("trace2", &tr, &tr);
    let parts = b.concat("harris_parts", &[&ac, &bb, &tr2]);
    let scores = b.conv(SCORES_OUTPUT, &parts, 1, 1, 1, 1, false);
    set(
        &mut b,
        &format!("{SCORES_OUTPUT}.weight"),
        vec![HARRIS_GAIN, -HARRIS_GAIN, -HARRIS_GAIN * HARRIS_K],
    )?;
    b.output(&scores);
    // Orientation energy: relu(cos t gx + sin t gy) for 8 directions.
    let g2 = b.concat("grad", &[&gx, &gy]);
    let ori = b.conv("orient", &g2, REFERENCE_ORIENTATIONS, 1, 1, 1, false);
    let w: Vec<f32> = (0..REFERENCE_ORIENTATIONS)
        .flat_map(|o| {
            let t = std::f32::consts::TAU * o as f32 / REFERENCE_ORIENTATIONS as f32;
            [t.cos(), t.sin()]
        })
        .collect();
    set(&mut b, "orient.weight", w)?;
    let ori = b.relu("orient_relu", &ori);
    let cells = b.avg_pool("cells", &ori, REFERENCE_CELL, REFERENCE_CELL);
    // 3 x 3 cells at stride 2 cells: an identity arrangement of the cell
    // histograms into one descriptor.
    let desc = b.conv("arrange", &cells, dim, REFERENCE_CELLS, 2, 1, false);
    let mut w = vec![0.0f32; dim * REFERENCE_ORIENTATIONS * REFERENCE_CELLS * REFERENCE_CELLS];
    let taps = REFERENCE_CELLS * REFERENCE_CELLS;
    for o in 0..REFERENCE_ORIENTATIONS {
        for t in 0..taps {
            let out = o * taps + t;
            w[(out * REFERENCE_ORIENTATIONS + o) * taps + t] = 1.0;
        }
    }
    set(&mut b, "arrange.weight", w)?;
    let desc = b.l2_normalize(DESCRIPTORS_OUTPUT, &desc);
    b.output(&desc);
    Ok(b.finish()?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::locate::{
        Elevation, LocateParams, MapImage, MapParams, frame_features_with, locate_features,
    };
    use crate::testing::{render_flat, texture};
    use skyloc_core::camera::{BrownDistortion, Intrinsics};
    use skyloc_core::pose::{EulerConvention, Pose};
    use skyloc_core::raster::GeoTransform;

    fn detector() -> LearnedDetector {
        let bytes = skyloc_nn::onnx::to_onnx_bytes(&reference_graph().unwrap()).unwrap();
        let model = Model::from_bytes(&bytes, "harris-hog.onnx", &InferOptions::default()).unwrap();
        LearnedDetector::from_model(model, LearnedParams::default(), "test".into()).unwrap()
    }

    #[test]
    fn reference_network_finds_corners_and_unit_descriptors() {
        let d = detector();
        assert_eq!(d.descriptor_dim(), 72);
        // A bright square on black: its four corners, nothing else.
        let (w, h) = (61, 45);
        let mut g = Gray::zeros(w, h);
        for y in 12..30 {
            for x in 20..44 {
                g.data[y * w + x] = 1.0;
            }
        }
        let f = d.detect(&g, None).unwrap();
        assert_eq!(f.len(), 4, "{:?}", f.keypoints);
        let mut corners: Vec<(f32, f32)> = f.keypoints.iter().map(|k| (k.x, k.y)).collect();
        corners.sort_by(|a, b| a.partial_cmp(b).unwrap());
        for ((x, y), (wx, wy)) in
            corners
                .iter()
                .zip([(19.5, 11.5), (19.5, 29.5), (43.5, 11.5), (43.5, 29.5)])
        {
            assert!(
                (x - wx).abs() <= 1.5 && (y - wy).abs() <= 1.5,
                "{corners:?}"
            );
        }
        for i in 0..f.len() {
            let n: f32 = f.descriptor(i).iter().map(|v| v * v).sum();
            assert!((n - 1.0).abs() < 1e-4);
            assert_eq!(f.keypoints[i].scale, 0.0);
        }
        // A mask hides what it covers; deterministic.
        let mask: Vec<bool> = (0..w * h).map(|i| i % w < 32).collect();
        let masked = d.detect(&g, Some(&mask)).unwrap();
        assert_eq!(masked.len(), 2);
        assert_eq!(d.detect(&g, None).unwrap(), f);
    }

    #[test]
    fn a_frame_localises_through_the_learned_plug_in() {
        let d = detector();
        let mut ortho = texture(480, 480, 5);
        ortho.geo = Some(GeoTransform::north_up(1000.0, 2000.0, 1.0, 1.0));
        let map =
            MapImage::with_detector(&ortho, &Elevation::Constant(0.0), &MapParams::default(), &d)
                .unwrap();
        assert!(
            map.features.dim() == 72 && map.features.len() > 200,
            "{}",
            map.features.len()
        );
        // The frame at the map's scale and heading (the reference network
        // is neither rotation nor scale invariant): 1 m/px at 200 m.
        let k = Intrinsics::new(320, 240, 200.0, 200.0, 160.0, 120.0).unwrap();
        let params = LocateParams::default();
        for (i, yaw) in [0.0f64, 3.0].into_iter().enumerate() {
            let angles = EulerConvention::YawPitchRoll {
                yaw,
                pitch: -88.0,
                roll: 1.0,
            };
            let pose =
                Pose::from_euler(&angles, [1230.0 + 20.0 * i as f64, 1770.0, 200.0]).unwrap();
            let frame = render_flat(&ortho, &pose, &k, 0.0).unwrap();
            let f = frame_features_with(&frame, &params, &d).unwrap();
            let res = locate_features(&f, &k, &BrownDistortion::default(), &map, &params).unwrap();
            let est = res
                .pose
                .unwrap_or_else(|| panic!("view {i}: {:?}", res.failure));
            let e = skyloc_core::pose::Pose::camera_center(&est)
                .iter()
                .zip(pose.camera_center())
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                .sqrt();
            let r = est.rotation.angle_to(&pose.rotation).to_degrees();
            eprintln!(
                "view {i}: {} keypoints, {} matches, {} inliers, {e:.3} m, {r:.3} deg",
                f.len(),
                res.matches,
                res.inliers
            );
            assert!(
                e < 1.0 && r < 0.5,
                "view {i}: {e} m, {r} deg, {} inliers",
                res.inliers
            );
        }
        // SIFT features against the learned map: refused, named.
        let frame = render_flat(
            &ortho,
            &Pose::from_euler(
                &EulerConvention::YawPitchRoll {
                    yaw: 0.0,
                    pitch: -90.0,
                    roll: 0.0,
                },
                [1230.0, 1770.0, 200.0],
            )
            .unwrap(),
            &k,
            0.0,
        )
        .unwrap();
        let sift = crate::locate::frame_features(&frame, &params).unwrap();
        let err =
            locate_features(&sift, &k, &BrownDistortion::default(), &map, &params).unwrap_err();
        assert!(err.to_string().contains("different lengths"), "{err}");
    }

    #[test]
    fn contracts_that_do_not_fit_are_named() {
        let mut c = reference_graph().unwrap().contract;
        assert!(layout(&c, "m.onnx").is_ok());
        c.task = "embed".into();
        let e = layout(&c, "m.onnx").unwrap_err().to_string();
        assert!(e.contains("m.onnx") && e.contains("keypoints"), "{e}");
        let mut c = reference_graph().unwrap().contract;
        c.extra = serde_json::json!({"score_stride": 1});
        assert!(
            layout(&c, "m")
                .unwrap_err()
                .to_string()
                .contains("descriptor_stride")
        );
        let mut c = reference_graph().unwrap().contract;
        c.outputs.swap(0, 1);
        assert!(layout(&c, "m").unwrap_err().to_string().contains("outputs"));
    }
}

//! A database of rendered views of the map: the EffiVGG descriptor of each
//! view with its camera pose, and the position estimate a frame gets from
//! its most similar views.
//!
//! Why: an absolute pose regressor does not generalise to new viewpoints
//! (docs/POSE.md), while the descriptor does carry place information. The
//! simulator renders any number of views of the map (ortho + elevation)
//! with exact poses, so the map side of retrieval can be drone-like views
//! instead of only nadir tiles. Density matters: on the held-out flight the
//! median error of the most similar view falls from 259 m with 400 views
//! to 108 m with 1,600 (docs/POSE.md has the full curve).
//!
//! **Estimate** ([`ViewIndex::estimate`]): the top `top_k` views by cosine
//! similarity, each weighted by `exp((s - s_best) / temperature)`; the view
//! with the largest weighted support (the weights of the top views within
//! `radius_m` of it) wins, first in rank order on ties; the estimate is the
//! weighted mean camera centre of its supporters and the rotation of the
//! most similar supporter. Mode seeking rather than a plain mean: the top
//! views of a frame often sit in two or three places, and their mean lies
//! between them.
//!
//! **Files** (one folder, e.g. next to the pose model): `views.npy`, the
//! descriptors (`n x dim`, f16, L2-normalised rows), and `views.json`
//! ([`ViewsFile`]: the poses, the flights they came from, and the digest
//! of the EffiVGG model that made the descriptors: descriptors of another
//! model are refused).
//!
//! Frames: the map frame of the flights (x east, y north, z up, metres);
//! poses world-to-camera.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use skyloc_core::pose::{Pose, Quat};
use skyloc_features::retrieve::top_k;
use skyloc_nn::Tensor;
use skyloc_nn::infer::Model;

use crate::data::input_norm;
use crate::data::load_flight;
use crate::{Error, Result};

/// Descriptor file of a view database.
pub const VIEWS_NPY: &str = "views.npy";
/// Pose file of a view database.
pub const VIEWS_JSON: &str = "views.json";
/// `format` of [`ViewsFile`].
pub const FORMAT: &str = "skyloc-views";
/// `version` of [`ViewsFile`].
pub const VERSION: u32 = 1;
/// Images embedded per batch when building.
const EMBED_CHUNK: usize = 256;
/// Largest deviation from unit length of a stored descriptor (f16 rounding
/// of a unit vector stays far below it).
const UNIT_TOLERANCE: f32 = 1e-2;

/// Settings of the estimate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ViewParams {
    /// Views considered.
    pub top_k: usize,
    /// Views within this distance (camera centres, horizontal) support each
    /// other, metres.
    pub radius_m: f64,
    /// Similarity temperature of the weights.
    pub temperature: f32,
}

/// Chosen on a validation flight (`--flight-seed 21`, 1,600 frames, not
/// the held-out test flight): median horizontal error 55 m, against 56 m
/// for `top_k` 10 and 60 m for 3; radius 50 m: 64 m, 200 m: 60 m;
/// temperature 0.05: 57 m.
impl Default for ViewParams {
    fn default() -> Self {
        Self {
            top_k: 5,
            radius_m: 100.0,
            temperature: 0.02,
        }
    }
}

impl ViewParams {
    /// Checks the settings.
    pub fn validate(&self) -> Result<()> {
        if self.top_k == 0 {
            return Err(Error::param("views.top_k", "must be >= 1"));
        }
        if !(self.radius_m.is_finite() && self.radius_m >= 0.0) {
            return Err(Error::param("views.radius_m", "must be finite and >= 0"));
        }
        if !(self.temperature.is_finite() && self.temperature > 0.0) {
            return Err(Error::param("views.temperature", "must be finite and > 0"));
        }
        Ok(())
    }
}

/// One stored view: its world-to-camera pose, in f32 (sub-millimetre
/// over tens of kilometres, far below the estimate's error; half the file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewPose {
    /// Rotation, `(w, x, y, z)`.
    pub q_wxyz: [f32; 4],
    /// Translation, metres.
    pub t: [f32; 3],
}

impl ViewPose {
    fn from_pose(p: &Pose) -> Self {
        Self {
            q_wxyz: p.rotation.to_array().map(|v| v as f32),
            t: p.translation.map(|v| v as f32),
        }
    }
}

/// Where the views came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewSource {
    /// Flight name (`flight.json` `name`).
    pub flight: String,
    /// Its frames in the database.
    pub frames: usize,
}

/// `views.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewsFile {
    /// [`FORMAT`].
    pub format: String,
    /// [`VERSION`].
    pub version: u32,
    /// BLAKE3 (hex) of the EffiVGG ONNX that made the descriptors.
    pub features_model: String,
    /// Input side of that model, pixels.
    pub input_size: usize,
    /// Descriptor length.
    pub dim: usize,
    /// The flights, in database order.
    pub sources: Vec<ViewSource>,
    /// One pose per descriptor row.
    pub poses: Vec<ViewPose>,
}

/// The position estimate of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewEstimate {
    /// Weighted mean camera centre of the supporting views (map frame).
    pub center: [f64; 3],
    /// Rotation of the most similar supporting view (world-to-camera).
    pub rotation: Quat,
    /// Database row of that view.
    pub best: usize,
    /// Its cosine similarity.
    pub score: f32,
    /// Supporting views (including itself).
    pub support: usize,
}

/// The database in memory.
#[derive(Debug, Clone)]
pub struct ViewIndex {
    /// Descriptors `[n, dim]`, rows L2-normalised.
    pub descriptors: Tensor,
    /// Camera poses, one per row.
    pub poses: Vec<Pose>,
    /// The file's metadata (its `poses` as read).
    pub meta: ViewsFile,
}

/// BLAKE3 (hex) of model bytes: the identity a view database records.
pub fn model_digest(model_bytes: &[u8]) -> String {
    blake3::hash(model_bytes).to_hex().to_string()
}

impl ViewIndex {
    /// Embeds every frame image of `flights` with `features` (its input
    /// side `size`; `model_bytes` are its ONNX bytes, recorded by digest).
    /// `progress` is called with (done, total).
    pub fn build(
        flights: &[PathBuf],
        features: &Model,
        model_bytes: &[u8],
        size: usize,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Self> {
        let norm = input_norm(features)?;
        let mut images = Vec::new();
        let mut poses = Vec::new();
        let mut sources = Vec::new();
        for f in flights {
            let (flight, samples) = load_flight(f)?;
            sources.push(ViewSource {
                flight: flight.name.clone(),
                frames: samples.len(),
            });
            for s in samples {
                images.push(s.image);
                poses.push(s.pose);
            }
        }
        if images.is_empty() {
            return Err(Error::param("flights", "no frames to build views from"));
        }
        let mut data = Vec::new();
        let mut dim = 0;
        for (i, chunk) in images.chunks(EMBED_CHUNK).enumerate() {
            let stack = skyloc_features::data::load_stack(chunk, size, &norm)?;
            let (d, dm) = skyloc_features::embed::embed_stack(features, &stack)?;
            dim = dm;
            data.extend(d);
            progress(
                (i * EMBED_CHUNK + chunk.len()).min(images.len()),
                images.len(),
            );
        }
        let n = poses.len();
        let meta = ViewsFile {
            format: FORMAT.into(),
            version: VERSION,
            features_model: model_digest(model_bytes),
            input_size: size,
            dim,
            sources,
            poses: poses.iter().map(ViewPose::from_pose).collect(),
        };
        // Store what the file will hold: descriptors rounded to f16.
        let bytes = skyloc_metrics::retrieval::io::encode_npy_f16(n, dim, &data);
        Self::from_parts(&meta_bytes(&meta)?, &bytes, Path::new("(new views)"))
    }

    /// Writes `views.npy` and `views.json` into `dir` (created), each
    /// atomically.
    pub fn write(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        let n = self.poses.len();
        let npy =
            skyloc_metrics::retrieval::io::encode_npy_f16(n, self.meta.dim, &self.descriptors.data);
        skyloc_core::fsutil::write_bytes_atomic(&dir.join(VIEWS_NPY), &npy)?;
        skyloc_core::fsutil::write_bytes_atomic(&dir.join(VIEWS_JSON), &meta_bytes(&self.meta)?)?;
        Ok(())
    }

    /// Reads a database folder.
    pub fn read(dir: &Path) -> Result<Self> {
        let jp = dir.join(VIEWS_JSON);
        let np = dir.join(VIEWS_NPY);
        let json = skyloc_core::fsutil::read_regular(&jp).map_err(|e| Error::io(&jp, e))?;
        let npy = skyloc_core::fsutil::read_regular(&np).map_err(|e| Error::io(&np, e))?;
        Self::from_parts(&json, &npy, dir)
    }

    /// Parses the two files' bytes (`origin` names them in errors).
    pub fn from_parts(json: &[u8], npy: &[u8], origin: &Path) -> Result<Self> {
        let jp = origin.join(VIEWS_JSON);
        let np = origin.join(VIEWS_NPY);
        let meta: ViewsFile =
            serde_json::from_slice(json).map_err(|e| Error::input(&jp, e.to_string()))?;
        if meta.format != FORMAT || meta.version != VERSION {
            return Err(Error::input(
                &jp,
                format!(
                    "format '{}' version {}, expected '{FORMAT}' version {VERSION}",
                    meta.format, meta.version
                ),
            ));
        }
        let m = skyloc_metrics::retrieval::io::parse_npy(npy).map_err(|e| Error::input(&np, e))?;
        if m.rows != meta.poses.len() || m.cols != meta.dim {
            return Err(Error::input(
                &np,
                format!(
                    "{} x {} descriptors, but {VIEWS_JSON} has {} poses of dimension {}",
                    m.rows,
                    m.cols,
                    meta.poses.len(),
                    meta.dim
                ),
            ));
        }
        if m.rows == 0 {
            return Err(Error::input(&np, "no views"));
        }
        for (i, row) in m.data.chunks_exact(m.cols.max(1)).enumerate() {
            let norm = row.iter().map(|v| v * v).sum::<f32>().sqrt();
            if (norm - 1.0).abs() > UNIT_TOLERANCE {
                return Err(Error::input(
                    &np,
                    format!("row {i}: descriptor norm {norm}, expected unit length"),
                ));
            }
        }
        let declared: usize = meta.sources.iter().map(|s| s.frames).sum();
        if declared != meta.poses.len() {
            return Err(Error::input(
                &jp,
                format!(
                    "sources list {declared} frames, but there are {} poses",
                    meta.poses.len()
                ),
            ));
        }
        let poses = meta
            .poses
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let [w, x, y, z] = p.q_wxyz.map(f64::from);
                let q = Quat::new(w, x, y, z)
                    .map_err(|e| Error::input(&jp, format!("pose {i}: {e}")))?;
                if !p.t.iter().all(|v| v.is_finite()) {
                    return Err(Error::input(
                        &jp,
                        format!("pose {i}: translation not finite"),
                    ));
                }
                Ok(Pose::new(q, p.t.map(f64::from)))
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            descriptors: Tensor::new(vec![m.rows, m.cols], m.data)?,
            poses,
            meta,
        })
    }

    /// Views in the database.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether the database is empty (never, once built or read).
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Refuses descriptors made by another model than `model_bytes` (or at
    /// another input size); `origin` names the database.
    pub fn check_model(&self, model_bytes: &[u8], size: usize, origin: &str) -> Result<()> {
        let digest = model_digest(model_bytes);
        if self.meta.features_model != digest || self.meta.input_size != size {
            return Err(Error::input(
                origin,
                format!(
                    "the views were embedded with EffiVGG {} at {} px, the pipeline uses {digest} at {size} px: rebuild them with `skyloc train views` (with the same `--features-run`)",
                    self.meta.features_model, self.meta.input_size
                ),
            ));
        }
        Ok(())
    }

    /// The position estimate of a frame from its descriptor (`[1, dim]` or
    /// `[dim]`, L2-normalised).
    pub fn estimate(&self, descriptor: &Tensor, p: &ViewParams) -> Result<ViewEstimate> {
        p.validate()?;
        let q = Tensor::new(vec![1, self.meta.dim], descriptor.data.clone())?;
        let hits = top_k(&q, &self.descriptors, p.top_k)?
            .into_iter()
            .next()
            .unwrap_or_default();
        let Some(first) = hits.first() else {
            return Err(Error::param("views", "no view retrieved"));
        };
        let s0 = first.score;
        let weights: Vec<f64> = hits
            .iter()
            .map(|h| f64::from((h.score - s0) / p.temperature).exp())
            .collect();
        let centres: Vec<[f64; 3]> = hits
            .iter()
            .map(|h| self.poses[h.index].camera_center())
            .collect();
        let near = |a: &[f64; 3], b: &[f64; 3]| (a[0] - b[0]).hypot(a[1] - b[1]) <= p.radius_m;
        let mut best = (0, f64::NEG_INFINITY);
        for (i, ci) in centres.iter().enumerate() {
            let support: f64 = centres
                .iter()
                .zip(&weights)
                .filter(|(cj, _)| near(ci, cj))
                .map(|(_, w)| w)
                .sum();
            if support > best.1 {
                best = (i, support);
            }
        }
        let anchor = centres[best.0];
        let members: Vec<usize> = (0..hits.len())
            .filter(|&j| near(&anchor, &centres[j]))
            .collect();
        let total: f64 = members.iter().map(|&j| weights[j]).sum();
        let mut center = [0.0; 3];
        for &j in &members {
            for (c, v) in center.iter_mut().zip(centres[j]) {
                *c += weights[j] * v / total;
            }
        }
        // Members are in rank order: the first is the most similar.
        let top = hits[members[0]];
        Ok(ViewEstimate {
            center,
            rotation: self.poses[top.index].rotation,
            best: top.index,
            score: top.score,
            support: members.len(),
        })
    }
}

fn meta_bytes(meta: &ViewsFile) -> Result<Vec<u8>> {
    let mut v = serde_json::to_vec(meta).map_err(Error::train)?;
    v.push(b'\n');
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A database of `n` views on a line along x, 50 m apart, with unit
    /// descriptors that get more similar to `e0` the nearer x is to 0.
    fn line(n: usize) -> ViewIndex {
        let dim = 4;
        let [w, x, y, z] = crate::data::NADIR_NORTH_UP;
        let q = Quat::new(w, x, y, z).unwrap();
        let mut data = Vec::new();
        let mut poses = Vec::new();
        for i in 0..n {
            let a = i as f32 * 0.1;
            data.extend_from_slice(&[a.cos(), a.sin(), 0.0, 0.0]);
            poses.push(Pose::from_rotation_and_center(
                q,
                [i as f64 * 50.0, 0.0, 200.0],
            ));
        }
        let meta = ViewsFile {
            format: FORMAT.into(),
            version: VERSION,
            features_model: model_digest(b"m"),
            input_size: 96,
            dim,
            sources: vec![ViewSource {
                flight: "line".into(),
                frames: n,
            }],
            poses: poses.iter().map(ViewPose::from_pose).collect(),
        };
        let npy = skyloc_metrics::retrieval::io::encode_npy_f16(n, dim, &data);
        ViewIndex::from_parts(&meta_bytes(&meta).unwrap(), &npy, Path::new("mem")).unwrap()
    }

    #[test]
    fn the_estimate_is_the_weighted_mode_of_the_top_views() {
        let v = line(10);
        let q = Tensor::new(vec![1, 4], vec![1.0, 0.0, 0.0, 0.0]).unwrap();
        let p = ViewParams {
            top_k: 3,
            radius_m: 60.0,
            temperature: 0.05,
        };
        let e = v.estimate(&q, &p).unwrap();
        assert_eq!(e.best, 0);
        // Views 0, 1, 2 (x = 0, 50, 100) are the top 3; view 1 is within
        // 60 m of both others, so it has the most support; the estimate is
        // the weighted mean of all three, nearest to x = 0.
        assert_eq!(e.support, 3);
        let s: Vec<f64> = (0..3).map(|i| f64::from((i as f32 * 0.1).cos())).collect();
        let w: Vec<f64> = s.iter().map(|si| ((si - s[0]) / 0.05).exp()).collect();
        let x = (w[1] * 50.0 + w[2] * 100.0) / w.iter().sum::<f64>();
        assert!((e.center[0] - x).abs() < 1.0, "{} vs {x}", e.center[0]);
        assert!((e.center[2] - 200.0).abs() < 1e-9);
        // A radius of 0 keeps the best view alone.
        let e = v
            .estimate(
                &q,
                &ViewParams {
                    radius_m: 0.0,
                    ..p.clone()
                },
            )
            .unwrap();
        assert_eq!((e.support, e.center[0]), (1, 0.0));
        assert!(
            v.estimate(&q, &ViewParams { top_k: 0, ..p })
                .unwrap_err()
                .to_string()
                .contains("top_k")
        );
    }

    #[test]
    fn the_files_round_trip_and_bad_ones_are_named() {
        let v = line(5);
        let dir = tempfile::tempdir().unwrap();
        v.write(dir.path()).unwrap();
        let r = ViewIndex::read(dir.path()).unwrap();
        assert_eq!(r.meta, v.meta);
        assert_eq!(r.descriptors.data, v.descriptors.data);
        r.check_model(b"m", 96, "db").unwrap();
        let e = r.check_model(b"other", 96, "db").unwrap_err().to_string();
        assert!(e.contains("db") && e.contains("skyloc train views"), "{e}");
        // One pose too many.
        let mut meta = v.meta.clone();
        meta.poses.push(meta.poses[0].clone());
        meta.sources[0].frames += 1;
        std::fs::write(dir.path().join(VIEWS_JSON), meta_bytes(&meta).unwrap()).unwrap();
        let e = ViewIndex::read(dir.path()).unwrap_err().to_string();
        assert!(e.contains(VIEWS_NPY) && e.contains("6 poses"), "{e}");
        // A descriptor that is not unit length.
        let npy = skyloc_metrics::retrieval::io::encode_npy_f16(1, 4, &[2.0, 0.0, 0.0, 0.0]);
        let mut meta = v.meta.clone();
        meta.poses.truncate(1);
        meta.sources[0].frames = 1;
        let e = ViewIndex::from_parts(&meta_bytes(&meta).unwrap(), &npy, Path::new("x"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("row 0") && e.contains("unit"), "{e}");
        // Not JSON.
        std::fs::write(dir.path().join(VIEWS_JSON), b"{").unwrap();
        let e = ViewIndex::read(dir.path()).unwrap_err().to_string();
        assert!(e.contains(VIEWS_JSON), "{e}");
    }
}

//! Recordings for the [Rerun](https://rerun.io) viewer (feature `rerun`).
//!
//! A [`Recording`] writes one `.rrd` file: static point clouds and paths,
//! and per-frame cameras (pose, pinhole, picture) and scalars on the
//! `frame` timeline. Open it with `rerun out.rrd` (the viewer of the same
//! version: `pip install rerun-sdk==0.36.3` or `cargo install rerun-cli
//! --version 0.36.3`).
//!
//! Pinned to rerun 0.36.3, the newest release that builds on Rust 1.95
//! (0.37 and later need a newer compiler), built without default features
//! (`sdk` and `rrd` only: no viewer, server or analytics).
//!
//! # Frames
//!
//! Entities live under `world`, which is right-handed, z up (the flights'
//! world frame, x east, y north, metres), shifted by the `origin` given to
//! [`Recording::create`] so that f32 positions keep millimetres far from
//! the world origin. Poses are world-to-camera (`x_cam = R x_world + t`,
//! docs/CONVENTIONS.md) and are logged as such (`ChildFromParent`); the
//! camera frame is x right, y down, z forward (Rerun's `RDF`, the pinhole
//! default). Recordings are not byte-deterministic: Rerun stamps each log
//! call with the wall clock.

use std::path::{Path, PathBuf};

use ::rerun as rr;
use skyloc_core::pose::Pose;

use crate::{Error, Result};

/// The timeline of per-frame data.
pub const FRAME_TIMELINE: &str = "frame";
/// The root entity of 3-D data.
pub const WORLD: &str = "world";

/// A camera view: intrinsics in pixels of the picture (if any) and the
/// picture itself.
#[derive(Debug, Clone, Copy)]
pub struct CameraView<'a> {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal lengths (fx, fy), pixels.
    pub focal: [f64; 2],
    /// Principal point (cx, cy), pixels (pixel-corner convention).
    pub principal: [f64; 2],
    /// The picture (RGB8, `width x height`), when it is shown.
    pub image: Option<&'a image::RgbImage>,
}

/// An open `.rrd` recording, written to a temporary file and renamed into
/// place by [`finish`](Self::finish) (a failed run leaves no partial
/// `.rrd`).
pub struct Recording {
    rec: rr::RecordingStream,
    tmp: PathBuf,
    path: PathBuf,
    origin: [f64; 3],
}

impl std::fmt::Debug for Recording {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recording")
            .field("path", &self.path)
            .field("origin", &self.origin)
            .finish_non_exhaustive()
    }
}

fn rr_error(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Rerun {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

impl Recording {
    /// Starts a recording of application `app` (a non-empty constant) at
    /// `path`; world positions are logged relative to `origin`.
    pub fn create(path: &Path, app: &'static str, origin: [f64; 3]) -> Result<Self> {
        if app.is_empty() {
            return Err(Error::invalid("rerun application id", "empty"));
        }
        if origin.iter().any(|v| !v.is_finite()) {
            return Err(Error::invalid(
                "rerun origin",
                format!("{origin:?} is not finite"),
            ));
        }
        let mut name = path.file_name().unwrap_or_default().to_os_string();
        name.push(".part");
        let tmp = path.with_file_name(name);
        let rec = rr::RecordingStreamBuilder::new(app)
            .save(&tmp)
            .map_err(|e| rr_error(path, e))?;
        let this = Self {
            rec,
            tmp,
            path: path.to_path_buf(),
            origin,
        };
        this.rec
            .log_static(WORLD, &rr::ViewCoordinates::RIGHT_HAND_Z_UP())
            .map_err(|e| this.err(e))?;
        Ok(this)
    }

    fn err(&self, e: impl std::fmt::Display) -> Error {
        rr_error(&self.path, e)
    }

    fn local(&self, p: [f64; 3]) -> [f32; 3] {
        [
            (p[0] - self.origin[0]) as f32,
            (p[1] - self.origin[1]) as f32,
            (p[2] - self.origin[2]) as f32,
        ]
    }

    /// Sets the `frame` timeline for the following per-frame logs.
    pub fn set_frame(&self, index: i64) {
        self.rec.set_time_sequence(FRAME_TIMELINE, index);
    }

    /// A static point cloud at `world/{entity}` (world coordinates), with
    /// optional per-point colours.
    pub fn points(
        &self,
        entity: &str,
        positions: &[[f64; 3]],
        colours: Option<&[[u8; 3]]>,
        radius: f32,
    ) -> Result<()> {
        if let Some(c) = colours
            && c.len() != positions.len()
        {
            return Err(Error::invalid(
                "rerun points",
                format!("{} colours for {} points", c.len(), positions.len()),
            ));
        }
        let mut arch =
            rr::Points3D::new(positions.iter().map(|&p| self.local(p))).with_radii([radius]);
        if let Some(c) = colours {
            arch = arch.with_colors(c.iter().map(|&[r, g, b]| rr::Color::from_rgb(r, g, b)));
        }
        self.rec
            .log_static(format!("{WORLD}/{entity}"), &arch)
            .map_err(|e| self.err(e))
    }

    /// A static path at `world/{entity}` through `centres` (world
    /// coordinates); `None` entries break it into separate strips.
    pub fn path(&self, entity: &str, centres: &[Option<[f64; 3]>], colour: [u8; 3]) -> Result<()> {
        let mut strips: Vec<Vec<[f32; 3]>> = vec![Vec::new()];
        for c in centres {
            match c {
                Some(p) => strips.last_mut().map_or((), |s| s.push(self.local(*p))),
                None => strips.push(Vec::new()),
            }
        }
        strips.retain(|s| s.len() >= 2);
        let [r, g, b] = colour;
        self.rec
            .log_static(
                format!("{WORLD}/{entity}"),
                &rr::LineStrips3D::new(strips).with_colors([rr::Color::from_rgb(r, g, b)]),
            )
            .map_err(|e| self.err(e))
    }

    /// A camera at `world/{entity}` for the current frame: its pose
    /// (world-to-camera), a pinhole and, when given, the picture at
    /// `world/{entity}/image`.
    pub fn camera(&self, entity: &str, pose: &Pose, view: &CameraView<'_>) -> Result<()> {
        let q = pose.rotation;
        let r = q.rotate(self.origin);
        let t = pose.translation;
        // x_cam = R (x_local + o) + t = R x_local + (R o + t).
        let t_local = [
            (t[0] + r[0]) as f32,
            (t[1] + r[1]) as f32,
            (t[2] + r[2]) as f32,
        ];
        let rotation =
            rr::Quaternion::from_xyzw([q.x() as f32, q.y() as f32, q.z() as f32, q.w() as f32]);
        let cam = format!("{WORLD}/{entity}");
        self.rec
            .log(
                cam.as_str(),
                &rr::Transform3D::from_translation_rotation(t_local, rotation)
                    .with_relation(rr::TransformRelation::ChildFromParent),
            )
            .map_err(|e| self.err(e))?;
        let img_entity = format!("{cam}/image");
        let [fx, fy] = view.focal;
        let [cx, cy] = view.principal;
        let pinhole = rr::Pinhole::new([
            [fx as f32, 0.0, 0.0],
            [0.0, fy as f32, 0.0],
            [cx as f32, cy as f32, 1.0],
        ])
        .with_resolution([view.width as f32, view.height as f32]);
        self.rec
            .log(img_entity.as_str(), &pinhole)
            .map_err(|e| self.err(e))?;
        if let Some(img) = view.image {
            if img.width() != view.width || img.height() != view.height {
                return Err(Error::invalid(
                    "rerun camera",
                    format!(
                        "picture {}x{} for a {}x{} camera",
                        img.width(),
                        img.height(),
                        view.width,
                        view.height
                    ),
                ));
            }
            self.rec
                .log(
                    img_entity.as_str(),
                    &rr::Image::from_rgb24(img.as_raw().clone(), [img.width(), img.height()]),
                )
                .map_err(|e| self.err(e))?;
        }
        Ok(())
    }

    /// A scalar (e.g. a position error) at `{entity}` for the current frame.
    pub fn scalar(&self, entity: &str, value: f64) -> Result<()> {
        self.rec
            .log(entity, &rr::Scalars::single(value))
            .map_err(|e| self.err(e))
    }

    /// Flushes the recording and moves it into place; returns its path.
    pub fn finish(self) -> Result<PathBuf> {
        self.rec.flush_blocking().map_err(|e| self.err(e))?;
        let Self { rec, tmp, path, .. } = self;
        drop(rec);
        std::fs::rename(&tmp, &path).map_err(|e| rr_error(&path, e))?;
        Ok(path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use skyloc_core::pose::Quat;

    #[test]
    fn a_recording_is_written_atomically_and_checks_its_input() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.rrd");
        let rec = Recording::create(&path, "skyloc-test", [1000.0, 2000.0, 0.0]).unwrap();
        rec.points(
            "map",
            &[[1000.0, 2000.0, 0.0], [1001.0, 2000.0, 1.0]],
            Some(&[[255, 0, 0], [0, 255, 0]]),
            0.1,
        )
        .unwrap();
        assert!(rec.points("bad", &[[0.0; 3]], Some(&[]), 0.1).is_err());
        rec.path(
            "truth",
            &[
                Some([1000.0, 2000.0, 50.0]),
                Some([1010.0, 2000.0, 50.0]),
                None,
            ],
            [0, 0, 255],
        )
        .unwrap();
        let img = image::RgbImage::from_pixel(8, 6, image::Rgb([10, 20, 30]));
        for i in 0..3 {
            rec.set_frame(i);
            let pose =
                Pose::from_rotation_and_center(Quat::IDENTITY, [1000.0 + i as f64, 2000.0, 50.0]);
            let view = CameraView {
                width: 8,
                height: 6,
                focal: [10.0, 10.0],
                principal: [4.0, 3.0],
                image: Some(&img),
            };
            rec.camera("truth/camera", &pose, &view).unwrap();
            rec.scalar("errors/run", i as f64).unwrap();
        }
        let wrong = CameraView {
            width: 9,
            height: 6,
            focal: [10.0, 10.0],
            principal: [4.0, 3.0],
            image: Some(&img),
        };
        assert!(
            rec.camera("truth/camera", &Pose::identity(), &wrong)
                .is_err()
        );
        // Nothing at the final path until finish.
        assert!(!path.exists());
        let out = rec.finish().unwrap();
        assert_eq!(out, path);
        let bytes = std::fs::read(&path).unwrap();
        // An .rrd file starts with the "RRF2" magic.
        assert!(bytes.len() > 1000, "{}", bytes.len());
        assert_eq!(&bytes[..4], b"RRF2");
        assert!(!dir.path().join("out.rrd.part").exists());
        assert!(Recording::create(&path, "x", [f64::NAN, 0.0, 0.0]).is_err());
        assert!(Recording::create(&path, "", [0.0; 3]).is_err());
    }
}

//! Small analytic scenes and camera helpers for the render and LiDAR tests.

use crate::Result;
use crate::scene::{LandCover, MAX_WINDOW_PIXELS, Scene, SceneInfo, SceneWindow};
use skyloc_core::camera::Intrinsics;
use skyloc_core::pose::Pose;

/// An axis-aligned box standing on the ground.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Block {
    pub min: [f64; 2],
    pub max: [f64; 2],
    /// Roof height above the plane's z at the box centre (absolute roof z
    /// = `top`).
    pub top: f64,
}

/// A plane `z = z0 + gx x + gy y` with an optional box and a smooth
/// analytic texture.
#[derive(Debug, Clone)]
pub(crate) struct TestScene {
    info: SceneInfo,
    pub z0: f64,
    pub gx: f64,
    pub gy: f64,
    pub block: Option<Block>,
    /// Wavelength scale of the texture, metres.
    pub scale: f64,
}

impl TestScene {
    pub fn plane(size: f64, z0: f64, gx: f64, gy: f64) -> Self {
        let (lo, hi) = (
            z0 + (gx.min(0.0) + gy.min(0.0)) * size,
            z0 + (gx.max(0.0) + gy.max(0.0)) * size,
        );
        Self {
            info: SceneInfo {
                name: "test plane".into(),
                min: [0.0, 0.0],
                max: [size, size],
                gsd: 0.1,
                height_range: (lo, hi),
                crs: None,
                has_labels: true,
            },
            z0,
            gx,
            gy,
            block: None,
            scale: 1.5,
        }
    }

    pub fn with_block(mut self, block: Block) -> Self {
        self.info.height_range.1 = self.info.height_range.1.max(block.top);
        self.block = Some(block);
        self
    }

    pub fn in_block(&self, x: f64, y: f64) -> bool {
        self.block
            .is_some_and(|b| x >= b.min[0] && x <= b.max[0] && y >= b.min[1] && y <= b.max[1])
    }

    /// Analytic ground height (ignores the extent).
    pub fn height(&self, x: f64, y: f64) -> f64 {
        match self.block {
            Some(b) if self.in_block(x, y) => b.top,
            _ => self.z0 + self.gx * x + self.gy * y,
        }
    }

    /// Analytic colour, real-valued.
    pub fn color(&self, x: f64, y: f64) -> [f64; 3] {
        let s = self.scale;
        [
            128.0 + 90.0 * (x / s + 0.3).sin(),
            128.0 + 90.0 * (y / (1.3 * s) - 0.7).sin(),
            128.0 + 60.0 * ((x + y) / (2.1 * s)).cos(),
        ]
    }

    pub fn color_u8(&self, x: f64, y: f64) -> [u8; 3] {
        self.color(x, y).map(|v| v.round().clamp(0.0, 255.0) as u8)
    }
}

impl Scene for TestScene {
    fn info(&self) -> &SceneInfo {
        &self.info
    }

    fn window(&self, min: [f64; 2], max: [f64; 2], gsd: f64) -> Result<SceneWindow> {
        let (origin, w, h) = SceneWindow::grid(min, max, gsd, MAX_WINDOW_PIXELS)?;
        let mut win = SceneWindow {
            origin,
            gsd,
            width: w,
            height: h,
            rgb: Vec::with_capacity(w * h),
            elevation: Vec::with_capacity(w * h),
            labels: Some(Vec::with_capacity(w * h)),
        };
        let mut labels = Vec::with_capacity(w * h);
        for r in 0..h {
            for c in 0..w {
                let [x, y] = win.pixel_center(c, r);
                if self.info.contains(x, y) {
                    win.rgb.push(self.color_u8(x, y));
                    win.elevation.push(self.height(x, y) as f32);
                    labels.push(if self.in_block(x, y) {
                        LandCover::Building as u8
                    } else {
                        LandCover::Grass as u8
                    });
                } else {
                    win.rgb.push([0; 3]);
                    win.elevation.push(f32::NAN);
                    labels.push(LandCover::Unknown as u8);
                }
            }
        }
        win.labels = Some(labels);
        Ok(win)
    }

    fn height_at(&self, x: f64, y: f64) -> Option<f64> {
        self.info.contains(x, y).then(|| self.height(x, y))
    }
}

fn normalize(v: [f64; 3]) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / n, v[1] / n, v[2] / n]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// A camera at `c` looking along `forward`, with the world direction
/// `up_hint` (not parallel to `forward`) towards the top of the image.
pub(crate) fn look(c: [f64; 3], forward: [f64; 3], up_hint: [f64; 3]) -> Pose {
    let f = normalize(forward);
    let d = f[0] * up_hint[0] + f[1] * up_hint[1] + f[2] * up_hint[2];
    let y = normalize([
        -up_hint[0] + d * f[0],
        -up_hint[1] + d * f[1],
        -up_hint[2] + d * f[2],
    ]);
    let x = cross(y, f);
    Pose::from_camera_center(&[x, y, f], c).unwrap()
}

/// A camera at `c` tilted `tilt_deg` from nadir towards north (image top =
/// north).
pub(crate) fn tilted_north(c: [f64; 3], tilt_deg: f64) -> Pose {
    let t = tilt_deg.to_radians();
    look(c, [0.0, t.sin(), -t.cos()], [0.0, t.cos(), t.sin()])
}

pub(crate) fn small_camera() -> Intrinsics {
    Intrinsics::from_fov(128, 96, 60.0).unwrap()
}

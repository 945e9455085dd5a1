//! Inputs with exact ground truth for tests, examples and benchmarks: an
//! aerial-like texture, and camera views of a map over flat ground.

use skyloc_core::camera::Intrinsics;
use skyloc_core::pose::Pose;
use skyloc_core::raster::Raster;
use skyloc_core::rng::SplitMix64;

/// Texture blobs per map pixel.
const BLOBS_PER_PIXEL: f64 = 1.0 / 120.0;

/// A deterministic aerial-like grey texture: blobs (canopy, roofs) of many
/// sizes and both signs on a mid-grey ground, `w` x `h` pixels, one band.
pub fn texture(w: usize, h: usize, seed: u64) -> Raster<u8> {
    let mut rng = SplitMix64::new(seed);
    let mut img = vec![0.5f32; w * h];
    for _ in 0..((w * h) as f64 * BLOBS_PER_PIXEL) as usize {
        let (cx, cy) = (rng.uniform() * w as f64, rng.uniform() * h as f64);
        let s = 1.5 + 6.0 * rng.uniform().powi(2);
        let a = (rng.uniform() - 0.5) * 0.8;
        let r = (3.0 * s).ceil() as isize;
        for dy in -r..=r {
            for dx in -r..=r {
                let (x, y) = (cx as isize + dx, cy as isize + dy);
                if x < 0 || y < 0 || x >= w as isize || y >= h as isize {
                    continue;
                }
                let d2 = (x as f64 - cx).powi(2) + (y as f64 - cy).powi(2);
                img[y as usize * w + x as usize] += (a * (-d2 / (2.0 * s * s)).exp()) as f32;
            }
        }
    }
    Raster {
        width: w,
        height: h,
        bands: 1,
        data: img
            .iter()
            .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
            .collect(),
        geo: None,
        crs: None,
        nodata: None,
    }
}

/// The view of camera `pose` (intrinsics `k`, no distortion) of the
/// georeferenced `map` lying flat at height `ground_z`: each pixel's ray
/// meets the plane and samples the map bilinearly (every band). Pixels
/// that see no map are 0. Errors when the map has no georeference.
pub fn render_flat(
    map: &Raster<u8>,
    pose: &Pose,
    k: &Intrinsics,
    ground_z: f64,
) -> crate::Result<Raster<u8>> {
    let geo = map
        .geo
        .ok_or_else(|| crate::Error::input("the map has no georeference"))?;
    let (mw, mh, bands) = (map.width, map.height, map.bands);
    let inv = pose.inverse();
    let c = pose.camera_center();
    let mut out = vec![0u8; k.width as usize * k.height as usize * bands];
    for v in 0..k.height {
        for u in 0..k.width {
            let ray = inv.transform_vector(k.unproject([f64::from(u) + 0.5, f64::from(v) + 0.5]));
            if ray[2] >= 0.0 {
                continue;
            }
            let t = (ground_z - c[2]) / ray[2];
            let Some([col, row]) = geo.map_to_pixel(c[0] + t * ray[0], c[1] + t * ray[1]) else {
                continue;
            };
            let (fc, fr) = (col - 0.5, row - 0.5);
            if fc < 0.0 || fr < 0.0 || fc >= (mw - 1) as f64 || fr >= (mh - 1) as f64 {
                continue;
            }
            let (c0, r0) = (fc.floor() as usize, fr.floor() as usize);
            let (ax, ay) = (fc - c0 as f64, fr - r0 as f64);
            let base = (v as usize * k.width as usize + u as usize) * bands;
            for b in 0..bands {
                let s = |cc: usize, rr: usize| f64::from(map.data[(rr * mw + cc) * bands + b]);
                let val = (1.0 - ay) * ((1.0 - ax) * s(c0, r0) + ax * s(c0 + 1, r0))
                    + ay * ((1.0 - ax) * s(c0, r0 + 1) + ax * s(c0 + 1, r0 + 1));
                out[base + b] = val.round() as u8;
            }
        }
    }
    Ok(Raster {
        width: k.width as usize,
        height: k.height as usize,
        bands,
        data: out,
        geo: None,
        crs: None,
        nodata: None,
    })
}

//! 16-bit depth PNGs with their metric scale, and plain 8/16-bit PNGs for
//! the reference variants. Every write is atomic.

use super::DepthMap;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use skyloc_core::fsutil::{read_file, read_text, write_bytes_atomic};
use skyloc_core::raster::{GeoTransform, Raster};
use std::path::{Path, PathBuf};

/// The PNG value of "no data" in [`write_depth_png`] files.
pub const DEPTH_PNG_NODATA: u16 = 0;

/// How to turn a [`write_depth_png`] file back into metres:
/// `value = offset_m + scale_m_per_unit * png`, for `png != 0`; 0 is no
/// data. Written as the sidecar JSON `<stem>.json` next to the PNG.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepthPngMeta {
    /// Metres per PNG unit.
    pub scale_m_per_unit: f64,
    /// Metres at PNG value 0 (never written: 0 is no data).
    pub offset_m: f64,
    /// The PNG value of "no data" (0).
    pub nodata: u16,
    /// Unit of the decoded values (`"m"`).
    pub units: String,
    /// What the values are (`"height"` or `"depth"`).
    pub quantity: String,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// GDAL geotransform of the grid in the cloud's frame, when known.
    pub geotransform: Option<[f64; 6]>,
}

/// The sidecar path of a depth PNG: the same path with extension `.json`.
pub fn depth_sidecar_path(png: &Path) -> PathBuf {
    png.with_extension("json")
}

fn encode_png<P>(path: &Path, img: &image::ImageBuffer<P, Vec<P::Subpixel>>) -> Result<Vec<u8>>
where
    P: image::Pixel + image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
{
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .map_err(|e| Error::Image {
        path: path.to_path_buf(),
        message: format!("PNG encoding failed: {e}"),
    })?;
    Ok(bytes)
}

fn dims(path: &Path, width: usize, height: usize) -> Result<(u32, u32)> {
    match (u32::try_from(width), u32::try_from(height)) {
        (Ok(w), Ok(h)) if w > 0 && h > 0 => Ok((w, h)),
        _ => Err(Error::Image {
            path: path.to_path_buf(),
            message: format!("cannot write a {width} x {height} PNG"),
        }),
    }
}

/// Write a one-band 16-bit raster as a grayscale PNG (atomically).
pub fn write_png_u16(path: &Path, img: &Raster<u16>) -> Result<()> {
    let (w, h) = dims(path, img.width, img.height)?;
    if img.bands != 1 {
        return Err(Error::params("write_png_u16: need a one-band raster"));
    }
    let buf = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(w, h, img.data.clone())
        .ok_or_else(|| Error::params("write_png_u16: raster data does not match its size"))?;
    write_bytes_atomic(path, &encode_png(path, &buf)?)?;
    Ok(())
}

/// Write a one-band 8-bit raster as a grayscale PNG (atomically).
pub fn write_png_u8(path: &Path, img: &Raster<u8>) -> Result<()> {
    let (w, h) = dims(path, img.width, img.height)?;
    if img.bands != 1 {
        return Err(Error::params("write_png_u8: need a one-band raster"));
    }
    let buf = image::ImageBuffer::<image::Luma<u8>, Vec<u8>>::from_raw(w, h, img.data.clone())
        .ok_or_else(|| Error::params("write_png_u8: raster data does not match its size"))?;
    write_bytes_atomic(path, &encode_png(path, &buf)?)?;
    Ok(())
}

/// The PNG units of a depth map: `round((v - offset) / scale)` clamped to
/// `1..=65535`, 0 where invalid.
pub fn encode_depth_u16(map: &DepthMap) -> Vec<u16> {
    map.values
        .data
        .iter()
        .zip(&map.valid)
        .map(|(&v, &ok)| {
            if !ok || !v.is_finite() {
                return DEPTH_PNG_NODATA;
            }
            let u = ((f64::from(v) - map.offset_m) / map.scale_m_per_unit).round();
            u.clamp(1.0, f64::from(u16::MAX)) as u16
        })
        .collect()
}

/// Write `map` as a 16-bit grayscale PNG at `path` and its sidecar
/// `<stem>.json` (both atomically); returns the metadata (also to be
/// recorded in the dataset's JSON). Decoding error is at most half a
/// unit, `scale_m_per_unit / 2`.
pub fn write_depth_png(path: &Path, map: &DepthMap) -> Result<DepthPngMeta> {
    if map.valid.len() != map.values.data.len() || map.values.bands != 1 {
        return Err(Error::params(
            "write_depth_png: the depth map's mask does not match its values",
        ));
    }
    if !(map.scale_m_per_unit.is_finite() && map.scale_m_per_unit > 0.0 && map.offset_m.is_finite())
    {
        return Err(Error::params(format!(
            "write_depth_png: invalid scale {} / offset {}",
            map.scale_m_per_unit, map.offset_m
        )));
    }
    let img = Raster::new(
        map.values.width,
        map.values.height,
        1,
        encode_depth_u16(map),
    )?;
    write_png_u16(path, &img)?;
    let meta = DepthPngMeta {
        scale_m_per_unit: map.scale_m_per_unit,
        offset_m: map.offset_m,
        nodata: DEPTH_PNG_NODATA,
        units: "m".to_string(),
        quantity: map.quantity.name().to_string(),
        width: map.values.width,
        height: map.values.height,
        geotransform: map.values.geo.map(|g| g.coeffs),
    };
    let json = serde_json::to_string_pretty(&meta)
        .map_err(|e| Error::params(format!("depth sidecar JSON: {e}")))?;
    write_bytes_atomic(&depth_sidecar_path(path), json.as_bytes())?;
    Ok(meta)
}

/// Read the sidecar of a depth PNG written by [`write_depth_png`].
pub fn read_depth_meta(png: &Path) -> Result<DepthPngMeta> {
    let side = depth_sidecar_path(png);
    let text = read_text(&side)?;
    serde_json::from_str(&text).map_err(|e| Error::input(&side, format!("bad depth sidecar: {e}")))
}

/// Read a 16-bit depth PNG with its metadata back into a [`DepthMap`].
pub fn read_depth_png(path: &Path, meta: &DepthPngMeta) -> Result<DepthMap> {
    let bytes = read_file(path)?;
    let img =
        image::load_from_memory_with_format(&bytes, image::ImageFormat::Png).map_err(|e| {
            Error::Image {
                path: path.to_path_buf(),
                message: format!("PNG decoding failed: {e}"),
            }
        })?;
    let image::DynamicImage::ImageLuma16(buf) = img else {
        return Err(Error::Image {
            path: path.to_path_buf(),
            message: "not a 16-bit grayscale PNG".to_string(),
        });
    };
    let (w, h) = (buf.width() as usize, buf.height() as usize);
    if (w, h) != (meta.width, meta.height) {
        return Err(Error::input(
            path,
            format!(
                "PNG is {w} x {h} but its metadata says {} x {}",
                meta.width, meta.height
            ),
        ));
    }
    let raw = buf.into_raw();
    let valid: Vec<bool> = raw.iter().map(|&u| u != meta.nodata).collect();
    let values: Vec<f32> = raw
        .iter()
        .map(|&u| {
            if u == meta.nodata {
                0.0
            } else {
                (meta.offset_m + meta.scale_m_per_unit * f64::from(u)) as f32
            }
        })
        .collect();
    let mut raster = Raster::new(w, h, 1, values)?;
    raster.geo = meta.geotransform.map(|coeffs| GeoTransform { coeffs });
    let quantity = match meta.quantity.as_str() {
        "depth" => super::SplatValue::Depth,
        _ => super::SplatValue::Height,
    };
    Ok(DepthMap {
        values: raster,
        valid,
        scale_m_per_unit: meta.scale_m_per_unit,
        offset_m: meta.offset_m,
        quantity,
    })
}

//! The float image the enhancer works on, and 8/16-bit grey/RGB file I/O.

use std::path::Path;

use image::{DynamicImage, ImageBuffer, Luma, Rgb};

use crate::{Error, Result};

/// BT.601 luma weights (R, G, B), as `skyloc_metrics::image::LUMA_BT601`.
pub const LUMA: [f32; 3] = [0.299, 0.587, 0.114];

/// Largest 8-bit sample.
const MAX_U8: f32 = 255.0;
/// Largest 16-bit sample.
const MAX_U16: f32 = 65535.0;

/// Sample depth of an image file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum BitDepth {
    /// 8 bits per sample.
    Eight,
    /// 16 bits per sample.
    Sixteen,
}

/// An interleaved image with samples in `[0, 1]`: 1 (grey) or 3 (RGB) channels.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// 1 (grey) or 3 (RGB).
    pub channels: usize,
    /// Row-major interleaved samples in `[0, 1]`.
    pub data: Vec<f32>,
}

impl Frame {
    /// A frame; errors unless the sizes agree, `channels` is 1 or 3 and the
    /// image is not empty.
    pub fn new(width: usize, height: usize, channels: usize, data: Vec<f32>) -> Result<Self> {
        if channels != 1 && channels != 3 {
            return Err(Error::param(
                "frame.channels",
                format!("{channels} channels; only grey (1) and RGB (3) are supported"),
            ));
        }
        if width == 0 || height == 0 {
            return Err(Error::param(
                "frame",
                format!("empty image {width} x {height}"),
            ));
        }
        if width
            .checked_mul(height)
            .and_then(|p| p.checked_mul(channels))
            != Some(data.len())
        {
            return Err(Error::param(
                "frame",
                format!("{} samples for {width} x {height} x {channels}", data.len()),
            ));
        }
        Ok(Self {
            width,
            height,
            channels,
            data,
        })
    }

    /// From 8-bit interleaved samples.
    pub fn from_u8(width: usize, height: usize, channels: usize, data: &[u8]) -> Result<Self> {
        Self::new(
            width,
            height,
            channels,
            data.iter().map(|&v| f32::from(v) / MAX_U8).collect(),
        )
    }

    /// From 16-bit interleaved samples.
    pub fn from_u16(width: usize, height: usize, channels: usize, data: &[u16]) -> Result<Self> {
        Self::new(
            width,
            height,
            channels,
            data.iter().map(|&v| f32::from(v) / MAX_U16).collect(),
        )
    }

    /// 8-bit samples (rounded, clamped).
    pub fn to_u8(&self) -> Vec<u8> {
        self.data
            .iter()
            .map(|&v| (v.clamp(0.0, 1.0) * MAX_U8).round() as u8)
            .collect()
    }

    /// 16-bit samples (rounded, clamped).
    pub fn to_u16(&self) -> Vec<u16> {
        self.data
            .iter()
            .map(|&v| (v.clamp(0.0, 1.0) * MAX_U16).round() as u16)
            .collect()
    }

    /// Number of pixels.
    pub fn pixels(&self) -> usize {
        self.width * self.height
    }

    /// Luminance plane (BT.601 for RGB, the channel itself for grey).
    pub fn luminance(&self) -> Vec<f32> {
        if self.channels == 1 {
            return self.data.clone();
        }
        self.data
            .chunks_exact(3)
            .map(|p| LUMA[0] * p[0] + LUMA[1] * p[1] + LUMA[2] * p[2])
            .collect()
    }

    /// Mean luminance in `[0, 1]`.
    pub fn mean_luminance(&self) -> f32 {
        let l = self.luminance();
        (l.iter().map(|&v| f64::from(v)).sum::<f64>() / l.len().max(1) as f64) as f32
    }

    /// RGB copy (grey replicated).
    pub fn to_rgb(&self) -> Frame {
        if self.channels == 3 {
            return self.clone();
        }
        Frame {
            width: self.width,
            height: self.height,
            channels: 3,
            data: self.data.iter().flat_map(|&v| [v, v, v]).collect(),
        }
    }

    /// Grey copy by luminance (RGB), or a clone (grey).
    pub fn to_grey(&self) -> Frame {
        Frame {
            width: self.width,
            height: self.height,
            channels: 1,
            data: self.luminance(),
        }
    }

    /// As a skyloc-metrics image with samples in `[0, 1]`.
    pub fn to_metrics(&self) -> Result<skyloc_metrics::image::Image> {
        Ok(skyloc_metrics::image::Image::new(
            self.width,
            self.height,
            self.channels,
            self.data.iter().map(|&v| f64::from(v)).collect(),
        )?)
    }

    /// An axis-aligned crop; errors when it leaves the frame.
    pub fn crop(&self, x: usize, y: usize, w: usize, h: usize) -> Result<Frame> {
        if x + w > self.width || y + h > self.height || w == 0 || h == 0 {
            return Err(Error::param(
                "crop",
                format!(
                    "{w} x {h} at ({x}, {y}) leaves the {} x {} frame",
                    self.width, self.height
                ),
            ));
        }
        let c = self.channels;
        let mut data = Vec::with_capacity(w * h * c);
        for r in y..y + h {
            let s = (r * self.width + x) * c;
            data.extend_from_slice(&self.data[s..s + w * c]);
        }
        Frame::new(w, h, c, data)
    }
}

/// Reads an 8- or 16-bit grey or RGB image (PNG, JPEG, TIFF). Alpha is
/// dropped; grey+alpha becomes grey. Errors name the file.
pub fn read_image(path: &Path) -> Result<(Frame, BitDepth)> {
    let bytes = skyloc_core::fsutil::read_regular(path).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let img = image::ImageReader::new(std::io::Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| Error::image(path, format!("cannot read: {e}")))?;
    if img.format().is_none() {
        return Err(Error::image(
            path,
            "not a supported image (PNG, JPEG or TIFF expected)",
        ));
    }
    let img = img
        .decode()
        .map_err(|e| Error::image(path, format!("corrupt or unsupported image: {e}")))?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let r = match &img {
        DynamicImage::ImageLuma8(b) => (Frame::from_u8(w, h, 1, b.as_raw())?, BitDepth::Eight),
        DynamicImage::ImageLumaA8(_) => (
            Frame::from_u8(w, h, 1, img.to_luma8().as_raw())?,
            BitDepth::Eight,
        ),
        DynamicImage::ImageRgb8(b) => (Frame::from_u8(w, h, 3, b.as_raw())?, BitDepth::Eight),
        DynamicImage::ImageRgba8(_) => (
            Frame::from_u8(w, h, 3, img.to_rgb8().as_raw())?,
            BitDepth::Eight,
        ),
        DynamicImage::ImageLuma16(b) => (Frame::from_u16(w, h, 1, b.as_raw())?, BitDepth::Sixteen),
        DynamicImage::ImageLumaA16(_) => (
            Frame::from_u16(w, h, 1, img.to_luma16().as_raw())?,
            BitDepth::Sixteen,
        ),
        DynamicImage::ImageRgb16(b) => (Frame::from_u16(w, h, 3, b.as_raw())?, BitDepth::Sixteen),
        DynamicImage::ImageRgba16(_) => (
            Frame::from_u16(w, h, 3, img.to_rgb16().as_raw())?,
            BitDepth::Sixteen,
        ),
        other => {
            return Err(Error::image(
                path,
                format!(
                    "unsupported sample type {:?} (8- or 16-bit grey or RGB expected)",
                    other.color()
                ),
            ));
        }
    };
    Ok(r)
}

/// Writes a frame as PNG (or TIFF / JPEG by extension; JPEG is 8-bit only),
/// atomically (temp file + rename).
pub fn write_image(path: &Path, frame: &Frame, depth: BitDepth) -> Result<()> {
    let ext = skyloc_core::fsutil::extension_lower(path);
    let (format, depth) = match ext.as_str() {
        "png" => (image::ImageFormat::Png, depth),
        "tif" | "tiff" => (image::ImageFormat::Tiff, depth),
        "jpg" | "jpeg" => (image::ImageFormat::Jpeg, BitDepth::Eight),
        other => {
            return Err(Error::image(
                path,
                format!("cannot write .{other} (png, tif or jpg expected)"),
            ));
        }
    };
    let (w, h) = (frame.width as u32, frame.height as u32);
    let bad = || Error::image(path, "internal: buffer size");
    let img: DynamicImage = match (frame.channels, depth) {
        (1, BitDepth::Eight) => ImageBuffer::<Luma<u8>, _>::from_raw(w, h, frame.to_u8())
            .ok_or_else(bad)?
            .into(),
        (1, BitDepth::Sixteen) => ImageBuffer::<Luma<u16>, _>::from_raw(w, h, frame.to_u16())
            .ok_or_else(bad)?
            .into(),
        (_, BitDepth::Eight) => ImageBuffer::<Rgb<u8>, _>::from_raw(w, h, frame.to_u8())
            .ok_or_else(bad)?
            .into(),
        (_, BitDepth::Sixteen) => ImageBuffer::<Rgb<u16>, _>::from_raw(w, h, frame.to_u16())
            .ok_or_else(bad)?
            .into(),
    };
    let mut buf = std::io::Cursor::new(Vec::new());
    img.write_to(&mut buf, format)
        .map_err(|e| Error::image(path, format!("cannot encode: {e}")))?;
    skyloc_core::fsutil::write_bytes_atomic(path, buf.get_ref())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_8_and_16_bit_grey_and_rgb() {
        let dir = tempfile::tempdir().unwrap();
        for (c, d) in [
            (1, BitDepth::Eight),
            (3, BitDepth::Eight),
            (1, BitDepth::Sixteen),
            (3, BitDepth::Sixteen),
        ] {
            let n = 5 * 4 * c;
            let data: Vec<f32> = (0..n).map(|i| i as f32 / n as f32).collect();
            let f = Frame::new(5, 4, c, data).unwrap();
            let p = dir.path().join(format!("x{c}{d:?}.png"));
            write_image(&p, &f, d).unwrap();
            let (g, gd) = read_image(&p).unwrap();
            assert_eq!(gd, d);
            assert_eq!(g.channels, c);
            let tol = if d == BitDepth::Eight {
                0.5 / 255.0
            } else {
                0.5 / 65535.0
            };
            for (a, b) in f.data.iter().zip(&g.data) {
                assert!((a - b).abs() <= tol + 1e-7);
            }
        }
    }

    #[test]
    fn bad_files_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("junk.png");
        std::fs::write(&p, b"definitely not an image").unwrap();
        let e = read_image(&p).unwrap_err().to_string();
        assert!(e.contains("junk.png"), "{e}");
        let missing = dir.path().join("missing.png");
        assert!(
            read_image(&missing)
                .unwrap_err()
                .to_string()
                .contains("missing.png")
        );
        // A truncated PNG.
        let f = Frame::new(8, 8, 3, vec![0.5; 192]).unwrap();
        let good = dir.path().join("good.png");
        write_image(&good, &f, BitDepth::Eight).unwrap();
        let bytes = std::fs::read(&good).unwrap();
        let cut = dir.path().join("cut.png");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        assert!(
            read_image(&cut)
                .unwrap_err()
                .to_string()
                .contains("cut.png")
        );
        assert!(Frame::new(2, 2, 2, vec![0.0; 8]).is_err());
    }
}

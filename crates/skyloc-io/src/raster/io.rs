//! Reading rasters from files: (Geo)TIFF through [`super::geotiff`], PNG and
//! JPEG (and the other formats the `image` crate decodes) with their
//! world-file and `.prj` sidecars ([`super::worldfile`]).
//!
//! The format is recognised by the file's first bytes, not its extension.
//! A georeference or CRS inside the file wins over a sidecar; sidecars are
//! consulted only for what the file does not say.

use super::geotiff;
use super::worldfile;
use super::{GeoTransform, Raster};
use crate::{Error, Location, Result};
use skyloc_core::crs::Crs;
use skyloc_core::elevation::ElevationModel;
use skyloc_core::fsutil;
use std::io::{BufReader, Cursor, Read};
use std::path::Path;

/// What a raster file holds, read from its header without decoding pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct RasterInfo {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Samples per pixel.
    pub bands: usize,
    /// Sample type: `u8`, `u16`, `i16`, `u32`, `i32`, `f32`, `f64`, ...
    pub sample_type: String,
    /// Pixel-to-map transform (corner-based), from the file or a world file.
    pub geo: Option<GeoTransform>,
    /// Coordinate reference system, from the file or a `.prj` sidecar.
    pub crs: Option<Crs>,
    /// The nodata value, when the file declares one.
    pub nodata: Option<f64>,
}

impl RasterInfo {
    /// Map-frame bounds `(min, max)` of the whole raster, when georeferenced.
    pub fn map_bounds(&self) -> Option<([f64; 2], [f64; 2])> {
        self.geo.map(|g| g.bounds(self.width, self.height))
    }
}

/// Bytes read to recognise a format.
const MAGIC_LEN: usize = 16;

/// Decompression ratio bound used to cap allocations of the `image` decoder.
const MAX_IMAGE_EXPANSION: u64 = 4096;
/// Allocation cap of the `image` decoder, bounds.
const MIN_IMAGE_ALLOC: u64 = 512 << 20;
const MAX_IMAGE_ALLOC: u64 = 32 << 30;

fn read_magic(path: &Path) -> Result<Vec<u8>> {
    let file = fsutil::open_regular(path)?;
    let mut magic = Vec::with_capacity(MAGIC_LEN);
    file.take(MAGIC_LEN as u64)
        .read_to_end(&mut magic)
        .map_err(|e| Error::io(path, e))?;
    Ok(magic)
}

/// Size, bands, sample type, georeference, CRS and nodata of a raster file,
/// without decoding its pixels. TIFF tags are read in place (the file is
/// not loaded whole); other formats report their header and sidecars.
pub fn read_info(path: impl AsRef<Path>) -> Result<RasterInfo> {
    let path = path.as_ref();
    let magic = read_magic(path)?;
    let mut info = if geotiff::is_tiff(&magic) {
        let file = fsutil::open_regular(path)?;
        let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
        geotiff::info_from(BufReader::new(file), len).map_err(|f| f.in_file(path))?
    } else {
        image_info(path)?
    };
    add_sidecars(path, &mut info.geo, &mut info.crs)?;
    Ok(info)
}

/// Read a raster file with every band as `f32` samples (interleaved).
/// TIFF sample types are converted with `as`; PNG/JPEG samples keep their
/// integer values (0-255 or 0-65535, not normalised).
pub fn read_f32(path: impl AsRef<Path>) -> Result<Raster<f32>> {
    let path = path.as_ref();
    let bytes = fsutil::read_file(path)?;
    let mut raster = if geotiff::is_tiff(&bytes) {
        geotiff::decode_f32(&bytes).map_err(|f| f.in_file(path))?
    } else {
        let (w, h, bands, data) = image_f32(path, &bytes)?;
        plain_raster(w, h, bands, data)
    };
    add_sidecars(path, &mut raster.geo, &mut raster.crs)?;
    Ok(raster)
}

/// Read a raster file with 8-bit samples (interleaved); 16-bit and float
/// images are an [`Error::Unsupported`] (use [`read_f32`]).
pub fn read_u8(path: impl AsRef<Path>) -> Result<Raster<u8>> {
    let path = path.as_ref();
    let bytes = fsutil::read_file(path)?;
    let mut raster = if geotiff::is_tiff(&bytes) {
        geotiff::decode_u8(&bytes).map_err(|f| f.in_file(path))?
    } else {
        let (w, h, bands, data) = image_u8(path, &bytes)?;
        plain_raster(w, h, bands, data)
    };
    add_sidecars(path, &mut raster.geo, &mut raster.crs)?;
    Ok(raster)
}

fn plain_raster<T>(width: usize, height: usize, bands: usize, data: Vec<T>) -> Raster<T> {
    Raster {
        width,
        height,
        bands,
        data,
        geo: None,
        crs: None,
        nodata: None,
    }
}

/// Fill a missing georeference from a world file and a missing CRS from a
/// `.prj` file next to `path`.
fn add_sidecars(path: &Path, geo: &mut Option<GeoTransform>, crs: &mut Option<Crs>) -> Result<()> {
    if geo.is_none()
        && let Some(wld) = worldfile::find_world_file(path)
    {
        *geo = Some(worldfile::read_world_file(&wld)?);
    }
    if crs.is_none()
        && let Some(prj) = worldfile::find_prj(path)
    {
        *crs = Some(worldfile::read_prj(&prj)?);
    }
    Ok(())
}

fn image_error(path: &Path, e: image::ImageError) -> Error {
    use image::ImageError as E;
    match e {
        E::Unsupported(u) => Error::unsupported(path, u.to_string()),
        E::Limits(l) => Error::unsupported(path, format!("image exceeds decoding limits: {l}")),
        E::IoError(io) if io.kind() != std::io::ErrorKind::UnexpectedEof => Error::io(path, io),
        other => Error::parse(path, Location::File, other.to_string()),
    }
}

fn image_limits(len: u64) -> image::Limits {
    let mut limits = image::Limits::default();
    let cap = len
        .saturating_mul(MAX_IMAGE_EXPANSION)
        .clamp(MIN_IMAGE_ALLOC, MAX_IMAGE_ALLOC);
    limits.max_alloc = Some(cap);
    limits
}

fn sample_type_of(color: image::ColorType) -> &'static str {
    use image::ColorType as C;
    match color {
        C::L8 | C::La8 | C::Rgb8 | C::Rgba8 => "u8",
        C::L16 | C::La16 | C::Rgb16 | C::Rgba16 => "u16",
        C::Rgb32F | C::Rgba32F => "f32",
        _ => "unknown",
    }
}

fn image_info(path: &Path) -> Result<RasterInfo> {
    use image::ImageDecoder;
    let file = fsutil::open_regular(path)?;
    let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let mut reader = image::ImageReader::new(BufReader::new(file))
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?;
    if reader.format().is_none() {
        return Err(Error::unsupported(path, "not a recognised raster format"));
    }
    reader.limits(image_limits(len));
    let decoder = reader.into_decoder().map_err(|e| image_error(path, e))?;
    let (w, h) = decoder.dimensions();
    let color = decoder.color_type();
    Ok(RasterInfo {
        width: w as usize,
        height: h as usize,
        bands: usize::from(color.channel_count()),
        sample_type: sample_type_of(color).to_string(),
        geo: None,
        crs: None,
        nodata: None,
    })
}

/// The first bytes of every JPEG (SOI and the first marker's prefix).
const JPEG_MAGIC: [u8; 3] = [0xFF, 0xD8, 0xFF];

/// Decodes a JPEG's entropy-coded data in strict mode and errors on any
/// fault: the `image` crate's decoder is lenient and turns a truncated or
/// bit-flipped file into grey or garbage pixels without a word, which a
/// map must never be.
fn check_jpeg(path: &Path, bytes: &[u8]) -> Result<()> {
    let options = zune_core::options::DecoderOptions::default()
        .set_strict_mode(true)
        .set_max_width(usize::MAX)
        .set_max_height(usize::MAX);
    let mut d = zune_jpeg::JpegDecoder::new_with_options(
        zune_core::bytestream::ZCursor::new(bytes),
        options,
    );
    d.decode().map(drop).map_err(|e| {
        Error::parse(
            path,
            skyloc_core::Location::Byte(0),
            format!("corrupt or truncated JPEG ({e})"),
        )
    })
}

fn decode_image(path: &Path, bytes: &[u8]) -> Result<image::DynamicImage> {
    if bytes.starts_with(&JPEG_MAGIC) {
        check_jpeg(path, bytes)?;
    }
    let mut reader = image::ImageReader::new(Cursor::new(bytes))
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?;
    if reader.format().is_none() {
        return Err(Error::unsupported(path, "not a recognised raster format"));
    }
    reader.limits(image_limits(bytes.len() as u64));
    reader.decode().map_err(|e| image_error(path, e))
}

type Decoded<T> = (usize, usize, usize, Vec<T>);

fn image_u8(path: &Path, bytes: &[u8]) -> Result<Decoded<u8>> {
    use image::DynamicImage as D;
    let img = decode_image(path, bytes)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let (bands, data) = match img {
        D::ImageLuma8(b) => (1, b.into_raw()),
        D::ImageLumaA8(b) => (2, b.into_raw()),
        D::ImageRgb8(b) => (3, b.into_raw()),
        D::ImageRgba8(b) => (4, b.into_raw()),
        other => {
            return Err(Error::unsupported(
                path,
                format!(
                    "{} samples where 8-bit were asked for (read as f32 instead)",
                    sample_type_of(other.color())
                ),
            ));
        }
    };
    Ok((w, h, bands, data))
}

fn image_f32(path: &Path, bytes: &[u8]) -> Result<Decoded<f32>> {
    use image::DynamicImage as D;
    fn conv<T: Copy + Into<f32>>(v: &[T]) -> Vec<f32> {
        v.iter().map(|&x| x.into()).collect()
    }
    let img = decode_image(path, bytes)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let (bands, data) = match img {
        D::ImageLuma8(b) => (1, conv(b.as_raw())),
        D::ImageLumaA8(b) => (2, conv(b.as_raw())),
        D::ImageRgb8(b) => (3, conv(b.as_raw())),
        D::ImageRgba8(b) => (4, conv(b.as_raw())),
        D::ImageLuma16(b) => (1, conv(b.as_raw())),
        D::ImageLumaA16(b) => (2, conv(b.as_raw())),
        D::ImageRgb16(b) => (3, conv(b.as_raw())),
        D::ImageRgba16(b) => (4, conv(b.as_raw())),
        D::ImageRgb32F(b) => (3, b.into_raw()),
        D::ImageRgba32F(b) => (4, b.into_raw()),
        other => {
            return Err(Error::unsupported(
                path,
                format!("image colour type {:?}", other.color()),
            ));
        }
    };
    Ok((w, h, bands, data))
}

/// A digital surface (or terrain) model: band 0 of an `f32` raster with its
/// valid height range computed once, so that [`ElevationModel::height_range`]
/// is O(1) (the plain `impl ElevationModel for Raster<f32>` scans all
/// samples on every call).
#[derive(Debug, Clone, PartialEq)]
pub struct Dsm {
    raster: Raster<f32>,
    range: (f64, f64),
}

impl Dsm {
    /// Wrap a raster (band 0 is the height), scanning it once for its range.
    pub fn new(raster: Raster<f32>) -> Self {
        let range = raster.valid_range(0).unwrap_or((0.0, 0.0));
        Self { raster, range }
    }

    /// Read a DSM file (see [`read_f32`]).
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        Ok(Self::new(read_f32(path)?))
    }

    /// The underlying raster.
    pub fn raster(&self) -> &Raster<f32> {
        &self.raster
    }

    /// The underlying raster, by value.
    pub fn into_raster(self) -> Raster<f32> {
        self.raster
    }
}

impl ElevationModel for Dsm {
    fn height_at(&self, x: f64, y: f64) -> Option<f64> {
        self.raster.height_at(x, y)
    }

    /// The range of the valid samples ((0, 0) when there are none).
    fn height_range(&self) -> (f64, f64) {
        self.range
    }

    fn resolution(&self) -> f64 {
        self.raster.resolution()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dsm_skips_nodata_and_nan_like_its_raster() {
        let mut r = Raster::new(3, 2, 1, vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]).unwrap();
        r.geo = Some(GeoTransform::north_up(100.0, 50.0, 2.0, 2.0));
        r.nodata = Some(-9999.0);
        r.data[1] = -9999.0;
        r.data[5] = f32::NAN;
        let dsm = Dsm::new(r.clone());
        assert_eq!(dsm.height_range(), (0.0, 4.0));
        assert_eq!(dsm.height_range(), r.height_range());
        assert_eq!(dsm.height_at(101.0, 49.0), Some(0.0));
        assert_eq!(dsm.height_at(101.5, 48.0), r.height_at(101.5, 48.0));
    }

    #[test]
    fn truncated_or_bit_flipped_jpegs_are_refused_and_real_ones_read() {
        let Some(dir) = skyloc_core::testing::shared_data("autzen") else {
            eprintln!("skipped: ../shared/data/autzen not found");
            return;
        };
        let src = dir.join("autzen.jpg");
        let good = read_u8(&src).unwrap();
        assert_eq!((good.width, good.height), (3248, 4385));
        if let Some(b) = skyloc_core::testing::shared_data("brighton/images") {
            for e in std::fs::read_dir(b).unwrap().flatten() {
                read_u8(e.path()).unwrap_or_else(|err| panic!("{err}"));
            }
        }
        let bytes = std::fs::read(&src).unwrap();
        let tmp = tempfile::tempdir().unwrap();
        // The audit's case: the first 447,790 bytes (it decoded as grey).
        let t = tmp.path().join("t.jpg");
        std::fs::write(&t, &bytes[..447_790]).unwrap();
        let e = read_u8(&t).unwrap_err().to_string();
        assert!(
            e.contains("t.jpg") && e.contains("corrupt or truncated JPEG"),
            "{e}"
        );
        // Bytes flipped inside the entropy-coded data.
        let mut flipped = bytes.clone();
        let mid = flipped.len() / 2;
        for b in &mut flipped[mid..mid + 64] {
            *b ^= 0x5A;
        }
        let f = tmp.path().join("f.jpg");
        std::fs::write(&f, &flipped).unwrap();
        let e = read_u8(&f).unwrap_err().to_string();
        assert!(e.contains("corrupt or truncated JPEG"), "{e}");
    }
    use crate::raster::geotiff::{WriteOptions, encode_f32};
    use skyloc_core::testing::shared_data;

    #[test]
    fn rgb_byte_info_and_pixels() {
        let Some(p) = shared_data("rasterio/RGB.byte.tif") else {
            return;
        };
        let info = read_info(&p).unwrap();
        assert_eq!((info.width, info.height, info.bands), (791, 718, 3));
        assert_eq!(info.sample_type, "u8");
        assert_eq!(info.nodata, Some(0.0));
        assert_eq!(info.crs.as_ref().and_then(|c| c.epsg), Some(32618));
        let geo = info.geo.unwrap();
        assert_eq!(
            geo.coeffs,
            [
                101985.0,
                300.0379266750948,
                0.0,
                2826915.0,
                0.0,
                -300.041782729805
            ]
        );
        let (min, max) = info.map_bounds().unwrap();
        assert_eq!(min[0], 101985.0);
        assert_eq!(max[1], 2826915.0);
        assert!((max[0] - (101985.0 + 791.0 * 300.0379266750948)).abs() < 1e-6);
        assert!((min[1] - (2826915.0 - 718.0 * 300.041782729805)).abs() < 1e-6);

        let r = read_u8(&p).unwrap();
        assert_eq!(
            (r.width, r.height, r.bands, r.data.len()),
            (791, 718, 3, 791 * 718 * 3)
        );
        assert_eq!(r.geo, info.geo);
        // The Landsat scene is a rotated rectangle with nodata (0) corners.
        assert_eq!(r.get(0, 0, 0), Some(0));
        let nonzero = r.data.iter().filter(|&&v| v != 0).count();
        assert!(nonzero > r.data.len() / 2, "{nonzero}");
        let f = read_f32(&p).unwrap();
        assert!(f.data.iter().zip(&r.data).all(|(&a, &b)| a == f32::from(b)));
    }

    /// `rgb1..4.tif` are the four quadrants of `RGB.byte.tif`: their
    /// georeferences tile the full image and their pixels equal its
    /// sub-blocks.
    #[test]
    fn rgb_quadrants_mosaic() {
        let Some(full) = shared_data("rasterio/RGB.byte.tif") else {
            return;
        };
        let full = read_u8(&full).unwrap();
        let full_geo = full.geo.unwrap();
        let mut covered = vec![false; full.width * full.height];
        for i in 1..=4 {
            let Some(p) = shared_data(&format!("rasterio/rgb{i}.tif")) else {
                return;
            };
            let q = read_u8(&p).unwrap();
            assert_eq!(q.bands, 3);
            let g = q.geo.unwrap();
            // Same pixel size, origin on the full image's pixel grid.
            assert_eq!(g.coeffs[1], full_geo.coeffs[1]);
            assert_eq!(g.coeffs[5], full_geo.coeffs[5]);
            let [c, r] = full_geo.map_to_pixel(g.coeffs[0], g.coeffs[3]).unwrap();
            let (col0, row0) = (c.round() as usize, r.round() as usize);
            assert!((c - col0 as f64).abs() < 1e-6 && (r - row0 as f64).abs() < 1e-6);
            let expected_origin = match i {
                1 => (0, 0),
                2 => (399, 0),
                3 => (0, 399),
                _ => (399, 399),
            };
            assert_eq!((col0, row0), expected_origin, "rgb{i}");
            assert_eq!(q.width, if col0 == 0 { 400 } else { 392 });
            assert_eq!(q.height, if row0 == 0 { 400 } else { 319 });
            let window = full.window(col0, row0, q.width, q.height).unwrap();
            assert_eq!(window.data, q.data, "rgb{i} pixels");
            for k in [0, 3] {
                assert!((window.geo.unwrap().coeffs[k] - g.coeffs[k]).abs() < 1e-6);
            }
            for row in row0..row0 + q.height {
                for col in col0..col0 + q.width {
                    covered[row * full.width + col] = true;
                }
            }
            // User-defined CRS: UTM 18N on the WGS 84 ellipsoid, no EPSG code.
            let crs = q.crs.unwrap();
            assert_eq!(crs.epsg, None);
            assert_eq!(crs.name(), Some("UTM Zone 18, Northern Hemisphere"));
            assert!(
                crs.wkt
                    .unwrap()
                    .contains("PARAMETER[\"central_meridian\",-75]")
            );
            assert_eq!(q.nodata, Some(0.0));
        }
        // The quadrants overlap by one column (399) and one row (399) and
        // together cover every pixel of the full image.
        assert!(covered.iter().all(|&c| c));
    }

    #[test]
    fn brighton_dsm_dtm() {
        let (Some(dsm), Some(dtm)) = (
            shared_data("brighton/odm/dsm.tif"),
            shared_data("brighton/odm/dtm.tif"),
        ) else {
            return;
        };
        for (p, name) in [(dsm, "dsm"), (dtm, "dtm")] {
            let info = read_info(&p).unwrap();
            assert_eq!(
                (info.width, info.height, info.bands),
                (212, 212, 1),
                "{name}"
            );
            assert_eq!(info.sample_type, "f32");
            assert_eq!(info.nodata, Some(-9999.0));
            assert_eq!(info.crs.as_ref().and_then(|c| c.epsg), Some(32615));
            assert_eq!(
                info.geo.unwrap().coeffs,
                [
                    576668.3651221254,
                    0.4337494238428024,
                    0.0,
                    5188205.85293994,
                    0.0,
                    -0.4128808660854428
                ]
            );
            let model = Dsm::open(&p).unwrap();
            let r = model.raster();
            let nodata = r.data.iter().filter(|&&v| v == -9999.0).count();
            let (lo, hi) = model.height_range();
            // Heights are in the vertical datum of the photos' GPS (cameras
            // at about 198 m, flown 40 m above ground): the beach and dunes
            // lie around 157-165 m, not at Lake Superior's 183 m above sea
            // level (the geoid is about 31 m below the ellipsoid there).
            assert!(
                lo > 150.0 && hi < 175.0 && hi - lo > 2.0,
                "{name}: {lo}..{hi}"
            );
            assert_eq!(model.height_range(), r.height_range());
            assert!((model.resolution() - 0.4128808660854428).abs() < 1e-12);
            // Centre of the grid: a valid height within the range.
            let [x, y] = r.pixel_to_map(106.5, 106.5).unwrap();
            let h = model.height_at(x, y).unwrap();
            assert!(h >= lo && h <= hi);
            // (The map round trip moves the point off the exact centre by
            // ~1e-10 px.)
            assert!((h - f64::from(r.get(106, 106, 0).unwrap())).abs() < 1e-6);
            // Outside the grid: none.
            let [x, y] = r.pixel_to_map(-1.0, 5.0).unwrap();
            assert_eq!(model.height_at(x, y), None);
            // Nodata pixels give none.
            if let Some(i) = r.data.iter().position(|&v| v == -9999.0) {
                let [x, y] = r
                    .pixel_to_map((i % 212) as f64 + 0.5, (i / 212) as f64 + 0.5)
                    .unwrap();
                assert_eq!(model.height_at(x, y), None);
            }
            eprintln!("{name}: heights {lo:.2}..{hi:.2} m, {nodata} nodata pixels");
        }
    }

    #[test]
    fn brighton_orthophoto_rgba() {
        let Some(p) = shared_data("brighton/odm/odm_orthophoto.tif") else {
            return;
        };
        let r = read_u8(&p).unwrap();
        assert_eq!((r.width, r.height, r.bands), (212, 212, 4));
        assert_eq!(r.crs.as_ref().and_then(|c| c.epsg), Some(32615));
        assert_eq!(
            r.geo.unwrap().coeffs,
            [
                576667.262871,
                0.5003290000000423,
                0.0,
                5188223.1477,
                0.0,
                -0.5001358962266372
            ]
        );
        // Alpha is 0 (outside the survey) or 255.
        let alpha: Vec<u8> = r.data.iter().skip(3).step_by(4).copied().collect();
        assert!(alpha.iter().all(|&a| a == 0 || a == 255));
        let opaque = alpha.iter().filter(|&&a| a == 255).count();
        assert!(opaque > alpha.len() / 4, "{opaque}");
        assert!(read_info(&p).unwrap().nodata.is_none());
    }

    #[test]
    fn autzen_jpeg_with_world_file() {
        let Some(p) = shared_data("autzen/autzen.jpg") else {
            return;
        };
        let info = read_info(&p).unwrap();
        assert_eq!((info.width, info.height, info.bands), (3248, 4385, 3));
        assert_eq!(info.sample_type, "u8");
        let expected = [
            635615.9278659122 - 0.5,
            1.0,
            0.0,
            853362.1430851521 + 0.5,
            0.0,
            -1.0,
        ];
        assert_eq!(info.geo.unwrap().coeffs, expected);
        assert_eq!(info.crs, None);
        let r = read_u8(&p).unwrap();
        assert_eq!((r.width, r.height, r.bands), (3248, 4385, 3));
        assert_eq!(r.data.len(), 3248 * 4385 * 3);
        assert_eq!(r.geo.unwrap().coeffs, expected);
        let mean = r.data.iter().map(|&v| f64::from(v)).sum::<f64>() / r.data.len() as f64;
        assert!(mean > 30.0 && mean < 220.0, "{mean}");
    }

    #[test]
    fn png_with_sidecars_and_errors() {
        let dir = tempfile::tempdir().unwrap();
        let png = dir.path().join("tile.png");
        let img = image::RgbImage::from_fn(5, 4, |x, y| image::Rgb([x as u8, y as u8, 7]));
        img.save(&png).unwrap();
        std::fs::write(
            dir.path().join("tile.pgw"),
            "0.5\n0\n0\n-0.5\n100.25\n199.75\n",
        )
        .unwrap();
        std::fs::write(
            dir.path().join("tile.prj"),
            r#"PROJCS["WGS 84 / UTM zone 15N",AUTHORITY["EPSG","32615"]]"#,
        )
        .unwrap();
        let info = read_info(&png).unwrap();
        assert_eq!((info.width, info.height, info.bands), (5, 4, 3));
        assert_eq!(
            info.geo.unwrap().coeffs,
            [100.0, 0.5, 0.0, 200.0, 0.0, -0.5]
        );
        assert_eq!(info.crs.unwrap().epsg, Some(32615));
        let r = read_u8(&png).unwrap();
        assert_eq!(r.get(4, 3, 0), Some(4));
        assert_eq!(r.get(4, 3, 1), Some(3));
        let f = read_f32(&png).unwrap();
        assert_eq!(f.get(2, 1, 2), Some(7.0));
        // 16-bit PNG: read_f32 keeps values, read_u8 refuses.
        let png16 = dir.path().join("g16.png");
        image::ImageBuffer::<image::Luma<u16>, _>::from_fn(3, 2, |x, y| {
            image::Luma([1000 * x as u16 + y as u16])
        })
        .save(&png16)
        .unwrap();
        assert_eq!(read_f32(&png16).unwrap().get(2, 1, 0), Some(2001.0));
        assert_eq!(read_info(&png16).unwrap().sample_type, "u16");
        assert!(matches!(read_u8(&png16), Err(Error::Unsupported { .. })));
        // Corrupt files name the file and never panic.
        let bad = dir.path().join("bad.png");
        let mut bytes = std::fs::read(&png).unwrap();
        bytes.truncate(bytes.len() / 2);
        std::fs::write(&bad, &bytes).unwrap();
        let e = read_u8(&bad).unwrap_err();
        assert!(e.to_string().contains("bad.png"), "{e}");
        let junk = dir.path().join("junk.tif");
        std::fs::write(&junk, b"II*\0\x08\0\0\0\xff\xff garbage").unwrap();
        let e = read_f32(&junk).unwrap_err();
        assert!(matches!(e, Error::Parse { .. }), "{e}");
        assert!(e.to_string().contains("junk.tif"));
        let txt = dir.path().join("notes.txt");
        std::fs::write(&txt, b"hello").unwrap();
        assert!(matches!(read_info(&txt), Err(Error::Unsupported { .. })));
        assert!(matches!(
            read_f32(dir.path().join("missing.tif")),
            Err(Error::Io { .. })
        ));
    }

    #[test]
    fn tiff_without_tags_uses_world_file() {
        let dir = tempfile::tempdir().unwrap();
        let tif = dir.path().join("plain.tif");
        let raster = Raster::new(3, 2, 1, vec![1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0]).unwrap();
        std::fs::write(&tif, encode_f32(&raster, &WriteOptions::default()).unwrap()).unwrap();
        assert_eq!(read_f32(&tif).unwrap().geo, None);
        std::fs::write(dir.path().join("plain.tfw"), "2\n0\n0\n-2\n11\n19\n").unwrap();
        let r = read_f32(&tif).unwrap();
        assert_eq!(r.geo.unwrap().coeffs, [10.0, 2.0, 0.0, 20.0, 0.0, -2.0]);
        assert_eq!(r.data, raster.data);
        assert_eq!(read_info(&tif).unwrap().geo, r.geo);
    }
}

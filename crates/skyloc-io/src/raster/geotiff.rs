//! GeoTIFF: TIFF images with a georeference in their tags.
//!
//! Reading decodes any sample type (8/16/32/64-bit unsigned or signed
//! integers, 16/32/64-bit floats), any band count, strips or tiles, chunky
//! or planar band layout, and every compression the `tiff` crate decodes
//! (none, LZW, Deflate, PackBits, JPEG, CCITT fax), with or without a
//! horizontal or floating-point predictor. Only the first image (IFD) of a
//! file is read; overviews and masks are ignored. Palette images, bit depths
//! below 8 and CIE Lab are reported as unsupported.
//!
//! The georeference comes from `ModelPixelScaleTag` + `ModelTiepointTag` or
//! `ModelTransformationTag`, and the GeoKey directory: `GTRasterTypeGeoKey`
//! (`PixelIsPoint` rasters are shifted by half a pixel so that the
//! [`GeoTransform`] is corner-based), `ProjectedCSTypeGeoKey` /
//! `GeographicTypeGeoKey` (EPSG code), and the citation keys (a CRS name, or
//! an `ESRI PE String = <WKT>`). `GDAL_NODATA` gives the nodata value. Ground
//! control points without a pixel scale are not a georeference here.
//! `VerticalUnitsGeoKey` is honoured: heights declared in international or
//! US survey feet are converted to metres when read as floats, unless the
//! horizontal unit (`ProjLinearUnitsGeoKey`) is that same unit (the map
//! then keeps one unit on every axis); any other declared unit is an error.
//!
//! Writing produces a GeoTIFF that GDAL reads: single- or multi-band `f32`
//! (or `u8`) samples, strips or tiles, uncompressed, Deflate, LZW or
//! PackBits, optionally with a predictor, with the georeference, EPSG code
//! (or WKT) and nodata value.

use super::{GeoTransform, Raster, RasterInfo};
use crate::{Error, Location, ParseError, Result};
use rayon::prelude::*;
use skyloc_core::crs::Crs;
use std::collections::BTreeMap;
use std::io::{Cursor, Read, Seek, Write};
use std::path::Path;
use tiff::decoder::{Decoder, DecodingResult, Limits};
use tiff::encoder::compression::{CompressionAlgorithm, Deflate, DeflateLevel, Lzw, Packbits};
use tiff::encoder::{DirectoryEncoder, TiffEncoder, TiffKind, TiffKindBig, TiffKindStandard};
use tiff::tags::Tag;
use tiff::{TiffError, TiffResult};

// ---------------------------------------------------------------- tags ----

/// TIFF tag numbers used here.
mod tag {
    pub const IMAGE_WIDTH: u16 = 256;
    pub const IMAGE_LENGTH: u16 = 257;
    pub const BITS_PER_SAMPLE: u16 = 258;
    pub const COMPRESSION: u16 = 259;
    pub const PHOTOMETRIC: u16 = 262;
    pub const STRIP_OFFSETS: u16 = 273;
    pub const SAMPLES_PER_PIXEL: u16 = 277;
    pub const ROWS_PER_STRIP: u16 = 278;
    pub const STRIP_BYTE_COUNTS: u16 = 279;
    pub const PLANAR_CONFIGURATION: u16 = 284;
    pub const PREDICTOR: u16 = 317;
    pub const TILE_WIDTH: u16 = 322;
    pub const TILE_LENGTH: u16 = 323;
    pub const TILE_OFFSETS: u16 = 324;
    pub const TILE_BYTE_COUNTS: u16 = 325;
    pub const EXTRA_SAMPLES: u16 = 338;
    pub const SAMPLE_FORMAT: u16 = 339;
    pub const MODEL_PIXEL_SCALE: u16 = 33550;
    pub const MODEL_TIEPOINT: u16 = 33922;
    pub const MODEL_TRANSFORMATION: u16 = 34264;
    pub const GEO_KEY_DIRECTORY: u16 = 34735;
    pub const GEO_DOUBLE_PARAMS: u16 = 34736;
    pub const GEO_ASCII_PARAMS: u16 = 34737;
    pub const GDAL_NODATA: u16 = 42113;
}

/// GeoKey ids and values used here.
mod geokey {
    pub const MODEL_TYPE: u16 = 1024;
    pub const RASTER_TYPE: u16 = 1025;
    pub const CITATION: u16 = 1026;
    pub const GEOGRAPHIC_TYPE: u16 = 2048;
    pub const GEOG_CITATION: u16 = 2049;
    pub const GEOG_ELLIPSOID: u16 = 2056;
    pub const PROJECTED_CS_TYPE: u16 = 3072;
    pub const PCS_CITATION: u16 = 3073;
    pub const PROJECTION: u16 = 3074;
    pub const PROJ_LINEAR_UNITS: u16 = 3076;
    pub const VERTICAL_UNITS: u16 = 4099;
    /// EPSG unit codes: metre, international foot, US survey foot.
    pub const UNIT_METRE: u16 = 9001;
    pub const UNIT_FOOT: u16 = 9002;
    pub const UNIT_US_SURVEY_FOOT: u16 = 9003;

    pub const MODEL_PROJECTED: u16 = 1;
    pub const MODEL_GEOGRAPHIC: u16 = 2;
    pub const RASTER_PIXEL_IS_AREA: u16 = 1;
    pub const RASTER_PIXEL_IS_POINT: u16 = 2;
    /// "User-defined" code.
    pub const USER_DEFINED: u16 = 32767;
    pub const ELLIPSOID_WGS84: u16 = 7030;
    pub const GCS_WGS84: u16 = 4326;
    /// `ProjectionGeoKey` codes of the UTM zones (north 16001-16060, south
    /// 16101-16160).
    pub const PROJ_UTM_NORTH_BASE: u16 = 16000;
    pub const PROJ_UTM_SOUTH_BASE: u16 = 16100;
    pub const UTM_ZONES: u16 = 60;

    pub const DIRECTORY_VERSION: u16 = 1;
    pub const KEY_REVISION: u16 = 1;
    pub const MINOR_REVISION: u16 = 0;
    /// Shorts per key entry and in the directory header.
    pub const ENTRY_LEN: usize = 4;
}

/// TIFF field values used here.
mod value {
    pub const COMPRESSION_NONE: u16 = 1;
    pub const COMPRESSION_LZW: u16 = 5;
    pub const COMPRESSION_DEFLATE: u16 = 8;
    pub const COMPRESSION_PACKBITS: u16 = 32773;
    pub const PHOTOMETRIC_MIN_IS_BLACK: u16 = 1;
    pub const PHOTOMETRIC_RGB: u16 = 2;
    pub const PLANAR_CHUNKY: u16 = 1;
    pub const PLANAR_SEPARATE: u16 = 2;
    pub const PREDICTOR_HORIZONTAL: u16 = 2;
    pub const PREDICTOR_FLOATING_POINT: u16 = 3;
    pub const SAMPLE_UINT: u16 = 1;
    pub const SAMPLE_INT: u16 = 2;
    pub const SAMPLE_FLOAT: u16 = 3;
    pub const SAMPLE_VOID: u16 = 4;
    pub const EXTRA_UNSPECIFIED: u16 = 0;
    pub const EXTRA_UNASSOCIATED_ALPHA: u16 = 2;
}

/// The prefix ESRI and GDAL use to store a WKT in a GeoTIFF citation key.
const ESRI_PE_PREFIX: &str = "ESRI PE String = ";

/// Upper bound of decompressed / compressed size for any TIFF codec
/// (Deflate tops out near 1032:1, LZW with 12-bit codes near 2730:1); a
/// header that promises more pixels than this could hold is corrupt.
const MAX_EXPANSION: u64 = 4096;

/// The largest decoded image accepted, in bytes.
const MAX_DECODED_BYTES: u64 = 32 << 30;

/// Target size of an uncompressed strip when writing.
const STRIP_TARGET_BYTES: usize = 64 * 1024;

/// TIFF requires tile sides to be multiples of this.
const TILE_MULTIPLE: u32 = 16;

/// Classic TIFF offsets are 32-bit; larger estimated outputs use BigTIFF.
const CLASSIC_TIFF_MAX_BYTES: u64 = 3 << 30;

// ------------------------------------------------------------- reading ----

/// The georeference of a GeoTIFF.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GeoReference {
    /// Corner-based pixel-to-map transform.
    pub geo: Option<GeoTransform>,
    /// The coordinate reference system.
    pub crs: Option<Crs>,
    /// The `GDAL_NODATA` value.
    pub nodata: Option<f64>,
    /// `VerticalUnitsGeoKey` as metres per unit, when it declares a unit
    /// other than the metre that the horizontal unit
    /// (`ProjLinearUnitsGeoKey`) does not share: float samples are
    /// converted to metres on reading. `None`: heights are kept as stored
    /// (metres, or the map's own unit when both axes share it).
    pub vertical_to_metres: Option<f64>,
}

/// Metres per unit of the EPSG unit codes a GeoTIFF may declare for
/// heights; `None` for a code not supported here.
fn metres_per_unit_code(code: u16) -> Option<f64> {
    match code {
        geokey::UNIT_METRE => Some(1.0),
        geokey::UNIT_FOOT => Some(0.3048),
        geokey::UNIT_US_SURVEY_FOOT => Some(1200.0 / 3937.0),
        _ => None,
    }
}

/// Why reading failed: a malformed file or an unsupported feature.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Failure {
    /// The bytes are malformed.
    Parse(ParseError),
    /// Well formed, but uses a feature we do not decode.
    Unsupported(String),
}

impl Failure {
    /// The full error for `path`.
    pub(crate) fn in_file(self, path: &Path) -> Error {
        match self {
            Self::Parse(e) => e.in_file(path),
            Self::Unsupported(what) => Error::unsupported(path, what),
        }
    }

    /// As a [`ParseError`] (unsupported features say so in the message).
    fn into_parse(self) -> ParseError {
        match self {
            Self::Parse(e) => e,
            Self::Unsupported(what) => {
                ParseError::new(Location::File, format!("unsupported: {what}"))
            }
        }
    }
}

impl From<ParseError> for Failure {
    fn from(e: ParseError) -> Self {
        Self::Parse(e)
    }
}

fn parse_fail(message: impl Into<String>) -> Failure {
    Failure::Parse(ParseError::new(Location::File, message))
}

fn tiff_failure(e: TiffError) -> Failure {
    match e {
        TiffError::UnsupportedError(u) => Failure::Unsupported(format!("TIFF feature: {u}")),
        TiffError::LimitsExceeded => {
            Failure::Unsupported("TIFF exceeds the decoder's size limits".to_string())
        }
        other => parse_fail(format!("TIFF: {other}")),
    }
}

/// True when `bytes` start with a TIFF or BigTIFF signature.
pub fn is_tiff(bytes: &[u8]) -> bool {
    matches!(
        bytes.get(..4),
        Some(b"II*\0" | b"MM\0*" | b"II+\0" | b"MM\0+")
    )
}

/// The georeference of an in-memory GeoTIFF (tags only; pixels are not
/// decoded).
pub fn read_georeference(bytes: &[u8]) -> std::result::Result<GeoReference, ParseError> {
    let (_, header) = open(Cursor::new(bytes), bytes.len() as u64).map_err(Failure::into_parse)?;
    Ok(header.georef)
}

/// Size, bands, sample type and georeference of an in-memory TIFF (tags
/// only; pixels are not decoded).
pub fn read_info_bytes(bytes: &[u8]) -> std::result::Result<RasterInfo, ParseError> {
    info_from(Cursor::new(bytes), bytes.len() as u64).map_err(Failure::into_parse)
}

/// Decode an in-memory TIFF into `f32` samples (all bands, interleaved);
/// integer and `f64` samples are converted with `as`.
pub fn read_bytes_f32(bytes: &[u8]) -> std::result::Result<Raster<f32>, ParseError> {
    decode_f32(bytes).map_err(Failure::into_parse)
}

/// Decode an in-memory TIFF with 8-bit unsigned samples (all bands,
/// interleaved); other sample types are an error.
pub fn read_bytes_u8(bytes: &[u8]) -> std::result::Result<Raster<u8>, ParseError> {
    decode_u8(bytes).map_err(Failure::into_parse)
}

/// What the first IFD says, before any pixel is decoded.
#[derive(Debug, Clone)]
struct Header {
    width: usize,
    height: usize,
    bands: usize,
    bits: u16,
    sample_format: u16,
    compression: u16,
    planar: u16,
    georef: GeoReference,
}

impl Header {
    fn sample_type(&self) -> String {
        let kind = match self.sample_format {
            value::SAMPLE_INT => "i",
            value::SAMPLE_FLOAT => "f",
            value::SAMPLE_UINT | value::SAMPLE_VOID => "u",
            _ => "unknown",
        };
        format!("{kind}{}", self.bits)
    }

    fn info(self) -> RasterInfo {
        RasterInfo {
            width: self.width,
            height: self.height,
            bands: self.bands,
            sample_type: self.sample_type(),
            geo: self.georef.geo,
            crs: self.georef.crs,
            nodata: self.georef.nodata,
        }
    }
}

/// Limits while reading tags: no value can be larger than the file.
fn header_limits(len: u64) -> Limits {
    // The tag reader holds list values as 32-byte `Value`s and counts them
    // against `decoding_buffer_size`.
    const VALUE_BYTES_BOUND: u64 = 64;
    let bound = usize::try_from(len).unwrap_or(usize::MAX);
    let mut limits = Limits::default();
    limits.decoding_buffer_size =
        usize::try_from(len.saturating_mul(VALUE_BYTES_BOUND)).unwrap_or(usize::MAX);
    limits.ifd_value_size = bound;
    limits.intermediate_buffer_size = bound;
    limits
}

/// Open a TIFF and read its first IFD's tags.
fn open<R: Read + Seek>(reader: R, len: u64) -> std::result::Result<(Decoder<R>, Header), Failure> {
    if len < 8 {
        return Err(parse_fail("too short for a TIFF header"));
    }
    let mut dec = Decoder::new(reader)
        .map_err(tiff_failure)?
        .with_limits(header_limits(len));
    // Re-read the first IFD under our limits (`new` used the defaults).
    dec.seek_to_image(0).map_err(tiff_failure)?;
    let (w, h) = dec.dimensions().map_err(tiff_failure)?;
    let bands = find_u16(&mut dec, tag::SAMPLES_PER_PIXEL)?.unwrap_or(1);
    let bits = find_u16_vec(&mut dec, tag::BITS_PER_SAMPLE)?.unwrap_or_else(|| vec![1]);
    let first_bits = *bits
        .first()
        .ok_or_else(|| parse_fail("empty BitsPerSample"))?;
    if bits.iter().any(|&b| b != first_bits) {
        return Err(Failure::Unsupported(format!(
            "bands of different bit depths {bits:?}"
        )));
    }
    let formats = find_u16_vec(&mut dec, tag::SAMPLE_FORMAT)?.unwrap_or_else(|| vec![1]);
    let sample_format = *formats
        .first()
        .ok_or_else(|| parse_fail("empty SampleFormat"))?;
    if formats.iter().any(|&f| f != sample_format) {
        return Err(Failure::Unsupported(format!(
            "bands of different sample formats {formats:?}"
        )));
    }
    let compression = find_u16(&mut dec, tag::COMPRESSION)?.unwrap_or(value::COMPRESSION_NONE);
    let planar = find_u16(&mut dec, tag::PLANAR_CONFIGURATION)?.unwrap_or(value::PLANAR_CHUNKY);
    let georef = georef_from_decoder(&mut dec)?;
    let header = Header {
        width: w as usize,
        height: h as usize,
        bands: usize::from(bands),
        bits: first_bits,
        sample_format,
        compression,
        planar,
        georef,
    };
    if header.width == 0 || header.height == 0 || header.bands == 0 {
        return Err(parse_fail(format!(
            "empty image: {} x {} pixels, {} bands",
            header.width, header.height, header.bands
        )));
    }
    Ok((dec, header))
}

pub(crate) fn info_from<R: Read + Seek>(
    reader: R,
    len: u64,
) -> std::result::Result<RasterInfo, Failure> {
    Ok(open(reader, len)?.1.info())
}

fn find_u16<R: Read + Seek>(
    dec: &mut Decoder<R>,
    id: u16,
) -> std::result::Result<Option<u16>, Failure> {
    dec.find_tag_unsigned::<u16>(Tag::from_u16_exhaustive(id))
        .map_err(|e| parse_fail(format!("tag {id}: {e}")))
}

fn find_u32<R: Read + Seek>(
    dec: &mut Decoder<R>,
    id: u16,
) -> std::result::Result<Option<u32>, Failure> {
    dec.find_tag_unsigned::<u32>(Tag::from_u16_exhaustive(id))
        .map_err(|e| parse_fail(format!("tag {id}: {e}")))
}

fn find_u16_vec<R: Read + Seek>(
    dec: &mut Decoder<R>,
    id: u16,
) -> std::result::Result<Option<Vec<u16>>, Failure> {
    dec.find_tag_unsigned_vec::<u16>(Tag::from_u16_exhaustive(id))
        .map_err(|e| parse_fail(format!("tag {id}: {e}")))
}

/// A numeric tag as `f64`s, whatever its TIFF type.
fn find_f64_vec<R: Read + Seek>(
    dec: &mut Decoder<R>,
    id: u16,
) -> std::result::Result<Option<Vec<f64>>, Failure> {
    let Some(v) = dec
        .find_tag(Tag::from_u16_exhaustive(id))
        .map_err(|e| parse_fail(format!("tag {id}: {e}")))?
    else {
        return Ok(None);
    };
    let mut out = Vec::new();
    flatten_f64(v, &mut out).ok_or_else(|| parse_fail(format!("tag {id} is not numeric")))?;
    Ok(Some(out))
}

fn flatten_f64(v: tiff::decoder::ifd::Value, out: &mut Vec<f64>) -> Option<()> {
    use tiff::decoder::ifd::Value as V;
    match v {
        V::List(items) => {
            for item in items {
                flatten_f64(item, out)?;
            }
        }
        V::Double(x) => out.push(x),
        V::Float(x) => out.push(f64::from(x)),
        V::Byte(x) => out.push(f64::from(x)),
        V::Short(x) => out.push(f64::from(x)),
        V::SignedByte(x) => out.push(f64::from(x)),
        V::SignedShort(x) => out.push(f64::from(x)),
        V::Signed(x) => out.push(f64::from(x)),
        V::Unsigned(x) => out.push(f64::from(x)),
        V::SignedBig(x) => out.push(x as f64),
        V::UnsignedBig(x) => out.push(x as f64),
        _ => return None,
    }
    Some(())
}

fn find_ascii<R: Read + Seek>(
    dec: &mut Decoder<R>,
    id: u16,
) -> std::result::Result<Option<String>, Failure> {
    match dec
        .find_tag(Tag::from_u16_exhaustive(id))
        .map_err(|e| parse_fail(format!("tag {id}: {e}")))?
    {
        None => Ok(None),
        Some(tiff::decoder::ifd::Value::Ascii(s)) => Ok(Some(s)),
        Some(_) => Err(parse_fail(format!("tag {id} is not ASCII"))),
    }
}

/// The raw GeoTIFF tags of an IFD.
#[derive(Debug, Clone, Default, PartialEq)]
struct GeoTags {
    pixel_scale: Option<Vec<f64>>,
    tiepoints: Option<Vec<f64>>,
    transformation: Option<Vec<f64>>,
    key_directory: Option<Vec<u16>>,
    double_params: Option<Vec<f64>>,
    ascii_params: Option<String>,
    nodata: Option<String>,
}

fn georef_from_decoder<R: Read + Seek>(
    dec: &mut Decoder<R>,
) -> std::result::Result<GeoReference, Failure> {
    let tags = GeoTags {
        pixel_scale: find_f64_vec(dec, tag::MODEL_PIXEL_SCALE)?,
        tiepoints: find_f64_vec(dec, tag::MODEL_TIEPOINT)?,
        transformation: find_f64_vec(dec, tag::MODEL_TRANSFORMATION)?,
        key_directory: find_u16_vec(dec, tag::GEO_KEY_DIRECTORY)?,
        double_params: find_f64_vec(dec, tag::GEO_DOUBLE_PARAMS)?,
        ascii_params: find_ascii(dec, tag::GEO_ASCII_PARAMS)?,
        nodata: find_ascii(dec, tag::GDAL_NODATA)?,
    };
    Ok(georef_from_tags(&tags)?)
}

/// The value of one GeoKey.
#[derive(Debug, Clone, PartialEq)]
enum KeyValue {
    Short(u16),
    Shorts(Vec<u16>),
    Doubles(Vec<f64>),
    Ascii(String),
}

fn geo_fail(message: impl Into<String>) -> ParseError {
    ParseError::new(Location::File, message)
}

/// Parse the GeoKey directory into key id -> value.
fn parse_geokeys(
    dir: &[u16],
    doubles: Option<&[f64]>,
    ascii: Option<&str>,
) -> std::result::Result<BTreeMap<u16, KeyValue>, ParseError> {
    let header = dir
        .get(..geokey::ENTRY_LEN)
        .ok_or_else(|| geo_fail("GeoKeyDirectory is shorter than its header"))?;
    if header.first() != Some(&geokey::DIRECTORY_VERSION) {
        return Err(geo_fail(format!(
            "GeoKeyDirectory version {} (expected 1)",
            header.first().copied().unwrap_or(0)
        )));
    }
    let count = usize::from(header.get(3).copied().unwrap_or(0));
    let body = dir
        .get(geokey::ENTRY_LEN..geokey::ENTRY_LEN + count * geokey::ENTRY_LEN)
        .ok_or_else(|| {
            geo_fail(format!(
                "GeoKeyDirectory declares {count} keys but holds {}",
                (dir.len() - geokey::ENTRY_LEN) / geokey::ENTRY_LEN
            ))
        })?;
    let mut keys = BTreeMap::new();
    for entry in body.chunks_exact(geokey::ENTRY_LEN) {
        let &[id, location, n, offset] = entry else {
            continue;
        };
        let (n, off) = (usize::from(n), usize::from(offset));
        let range = off..off + n;
        let value = match location {
            0 => KeyValue::Short(offset),
            tag::GEO_DOUBLE_PARAMS => KeyValue::Doubles(
                doubles
                    .and_then(|d| d.get(range))
                    .ok_or_else(|| geo_fail(format!("GeoKey {id} points outside GeoDoubleParams")))?
                    .to_vec(),
            ),
            tag::GEO_ASCII_PARAMS => {
                let bytes = ascii.and_then(|a| a.as_bytes().get(range)).ok_or_else(|| {
                    geo_fail(format!("GeoKey {id} points outside GeoAsciiParams"))
                })?;
                let text = String::from_utf8_lossy(bytes);
                KeyValue::Ascii(text.trim_end_matches(['|', '\0']).trim().to_string())
            }
            tag::GEO_KEY_DIRECTORY => KeyValue::Shorts(
                dir.get(range)
                    .ok_or_else(|| geo_fail(format!("GeoKey {id} points outside GeoKeyDirectory")))?
                    .to_vec(),
            ),
            // Keys stored in other tags are not used here.
            _ => continue,
        };
        keys.insert(id, value);
    }
    Ok(keys)
}

fn key_short(keys: &BTreeMap<u16, KeyValue>, id: u16) -> Option<u16> {
    match keys.get(&id)? {
        KeyValue::Short(v) => Some(*v),
        KeyValue::Shorts(v) => v.first().copied(),
        _ => None,
    }
}

fn key_ascii(keys: &BTreeMap<u16, KeyValue>, id: u16) -> Option<&str> {
    match keys.get(&id)? {
        KeyValue::Ascii(s) if !s.is_empty() => Some(s.as_str()),
        _ => None,
    }
}

/// An EPSG code from a GeoKey value (0 = undefined, 32767 = user-defined).
fn defined_code(code: Option<u16>) -> Option<u32> {
    code.filter(|&c| c != 0 && c < geokey::USER_DEFINED)
        .map(u32::from)
}

fn georef_from_tags(tags: &GeoTags) -> std::result::Result<GeoReference, ParseError> {
    let keys = match &tags.key_directory {
        Some(dir) => parse_geokeys(
            dir,
            tags.double_params.as_deref(),
            tags.ascii_params.as_deref(),
        )?,
        None => BTreeMap::new(),
    };
    let mut geo = transform_from_tags(tags)?;
    if let Some(g) = geo.as_mut()
        && key_short(&keys, geokey::RASTER_TYPE) == Some(geokey::RASTER_PIXEL_IS_POINT)
    {
        // The tie point is the centre of a pixel: move to its corner.
        let [x0, a, b, y0, c, d] = g.coeffs;
        g.coeffs = [x0 - 0.5 * (a + b), a, b, y0 - 0.5 * (c + d), c, d];
    }
    let crs = crs_from_keys(&keys);
    let nodata = match tags.nodata.as_deref() {
        None => None,
        Some(text) => {
            let t = text.trim_matches(|c: char| c == '\0' || c.is_whitespace());
            if t.is_empty() {
                None
            } else {
                Some(t.parse::<f64>().map_err(|_| {
                    geo_fail(format!(
                        "GDAL_NODATA is not a number: '{}'",
                        t.chars().take(40).collect::<String>()
                    ))
                })?)
            }
        }
    };
    let vertical_to_metres = match key_short(&keys, geokey::VERTICAL_UNITS) {
        None | Some(geokey::USER_DEFINED) => None,
        Some(code) => {
            let k = metres_per_unit_code(code).ok_or_else(|| {
                geo_fail(format!(
                    "VerticalUnitsGeoKey declares unit EPSG:{code}, which skyloc does not convert (metre 9001, foot 9002, US survey foot 9003)"
                ))
            })?;
            let shared = key_short(&keys, geokey::PROJ_LINEAR_UNITS) == Some(code);
            (code != geokey::UNIT_METRE && !shared).then_some(k)
        }
    };
    Ok(GeoReference {
        geo,
        crs,
        nodata,
        vertical_to_metres,
    })
}

fn transform_from_tags(tags: &GeoTags) -> std::result::Result<Option<GeoTransform>, ParseError> {
    const MATRIX_LEN: usize = 16;
    const TIEPOINT_LEN: usize = 6;
    const SCALE_MIN_LEN: usize = 2;
    let coeffs = if let Some(m) = &tags.transformation {
        let m = m.get(..MATRIX_LEN).ok_or_else(|| {
            geo_fail(format!(
                "ModelTransformationTag has {} values, expected {MATRIX_LEN}",
                m.len()
            ))
        })?;
        [m[3], m[0], m[1], m[7], m[4], m[5]]
    } else if let (Some(scale), Some(tie)) = (&tags.pixel_scale, &tags.tiepoints) {
        let s = scale.get(..SCALE_MIN_LEN).ok_or_else(|| {
            geo_fail(format!(
                "ModelPixelScaleTag has {} values, expected 3",
                scale.len()
            ))
        })?;
        let t = tie.get(..TIEPOINT_LEN).ok_or_else(|| {
            geo_fail(format!(
                "ModelTiepointTag has {} values, expected a multiple of {TIEPOINT_LEN}",
                tie.len()
            ))
        })?;
        let (sx, sy) = (s[0], s[1]);
        [t[3] - t[0] * sx, sx, 0.0, t[4] + t[1] * sy, 0.0, -sy]
    } else {
        // No georeference (tie points alone are ground control points).
        return Ok(None);
    };
    if coeffs.iter().any(|c| !c.is_finite()) {
        return Err(geo_fail(format!("georeference is not finite: {coeffs:?}")));
    }
    let [_, a, b, _, c, d] = coeffs;
    let det = a * d - b * c;
    if det == 0.0 || !det.is_finite() {
        return Err(geo_fail(format!(
            "georeference is degenerate (zero pixel size): {coeffs:?}"
        )));
    }
    Ok(Some(GeoTransform { coeffs }))
}

/// A `"`-free version of a name for use inside WKT.
fn wkt_name(name: &str) -> String {
    name.replace('"', "'")
}

/// The CRS the GeoKeys describe.
fn crs_from_keys(keys: &BTreeMap<u16, KeyValue>) -> Option<Crs> {
    if keys.is_empty() {
        return None;
    }
    let model = key_short(keys, geokey::MODEL_TYPE);
    let projected = defined_code(key_short(keys, geokey::PROJECTED_CS_TYPE));
    let geographic = defined_code(key_short(keys, geokey::GEOGRAPHIC_TYPE));
    let epsg = projected.or(if model == Some(geokey::MODEL_PROJECTED) {
        None
    } else {
        geographic
    });
    let citations = [
        geokey::PCS_CITATION,
        geokey::CITATION,
        geokey::GEOG_CITATION,
    ];
    // A WKT stored as an ESRI PE string wins (it is the most complete).
    for id in citations {
        if let Some(text) = key_ascii(keys, id)
            && let Some(pos) = text.find(ESRI_PE_PREFIX)
        {
            let mut crs = Crs::from_wkt(&text[pos + ESRI_PE_PREFIX.len()..]);
            if epsg.is_some() {
                crs.epsg = epsg;
            }
            return Some(crs);
        }
    }
    if let Some(code) = epsg {
        return Some(Crs::from_epsg(code));
    }
    let name = key_ascii(keys, geokey::PCS_CITATION)
        .or_else(|| key_ascii(keys, geokey::CITATION))
        .or_else(|| key_ascii(keys, geokey::GEOG_CITATION));
    if let Some(wkt) = utm_wkt(keys, name) {
        return Some(Crs::from_wkt(wkt));
    }
    let name = wkt_name(name?);
    let wkt = if model == Some(geokey::MODEL_GEOGRAPHIC) {
        format!("GEOGCS[\"{name}\"]")
    } else {
        format!("PROJCS[\"{name}\"]")
    };
    Some(Crs::from_wkt(wkt))
}

/// A WKT1 for a user-defined CRS that is a UTM projection
/// (`ProjectionGeoKey` 160zz / 161zz) on the WGS 84 ellipsoid, as files
/// with an unnamed datum carry it.
fn utm_wkt(keys: &BTreeMap<u16, KeyValue>, name: Option<&str>) -> Option<String> {
    const UTM_SCALE: f64 = 0.9996;
    const UTM_FALSE_EASTING: f64 = 500_000.0;
    const UTM_FALSE_NORTHING_SOUTH: f64 = 10_000_000.0;
    const ZONE_WIDTH_DEG: i32 = 6;
    const ZONE_1_WEST_DEG: i32 = 183;
    let projection = key_short(keys, geokey::PROJECTION)?;
    let (zone, north) = if projection > geokey::PROJ_UTM_NORTH_BASE
        && projection <= geokey::PROJ_UTM_NORTH_BASE + geokey::UTM_ZONES
    {
        (projection - geokey::PROJ_UTM_NORTH_BASE, true)
    } else if projection > geokey::PROJ_UTM_SOUTH_BASE
        && projection <= geokey::PROJ_UTM_SOUTH_BASE + geokey::UTM_ZONES
    {
        (projection - geokey::PROJ_UTM_SOUTH_BASE, false)
    } else {
        return None;
    };
    let wgs84 = key_short(keys, geokey::GEOG_ELLIPSOID) == Some(geokey::ELLIPSOID_WGS84)
        || key_short(keys, geokey::GEOGRAPHIC_TYPE) == Some(geokey::GCS_WGS84);
    if !wgs84 {
        return None;
    }
    let hemisphere = if north { "Northern" } else { "Southern" };
    let default_name = format!("UTM Zone {zone}, {hemisphere} Hemisphere");
    let name = wkt_name(name.unwrap_or(&default_name));
    let geog = key_ascii(keys, geokey::GEOG_CITATION)
        .map(|c| {
            c.strip_prefix("GCS Name = ")
                .and_then(|rest| rest.split('|').next())
                .unwrap_or(c)
        })
        .map(wkt_name)
        .unwrap_or_else(|| "unknown".to_string());
    let central = i32::from(zone) * ZONE_WIDTH_DEG - ZONE_1_WEST_DEG;
    let false_northing = if north { 0.0 } else { UTM_FALSE_NORTHING_SOUTH };
    Some(format!(
        "PROJCS[\"{name}\",GEOGCS[\"{geog}\",DATUM[\"unknown\",SPHEROID[\"WGS 84\",6378137,298.257223563]],\
         PRIMEM[\"Greenwich\",0],UNIT[\"degree\",0.0174532925199433]],PROJECTION[\"Transverse_Mercator\"],\
         PARAMETER[\"latitude_of_origin\",0],PARAMETER[\"central_meridian\",{central}],\
         PARAMETER[\"scale_factor\",{UTM_SCALE}],PARAMETER[\"false_easting\",{UTM_FALSE_EASTING}],\
         PARAMETER[\"false_northing\",{false_northing}],UNIT[\"metre\",1]]"
    ))
}

/// Decode all samples of the first image, checking sizes first.
fn decode_samples(
    mut dec: Decoder<Cursor<&[u8]>>,
    header: &Header,
    data: &[u8],
) -> std::result::Result<DecodingResult, Failure> {
    let len = data.len() as u64;
    let float = header.sample_format == value::SAMPLE_FLOAT;
    let supported = match header.bits {
        8 => !float,
        16 | 32 | 64 => true,
        _ => false,
    };
    if !supported {
        return Err(Failure::Unsupported(format!(
            "{}-bit {} samples",
            header.bits,
            if float { "float" } else { "integer" }
        )));
    }
    if !matches!(header.planar, value::PLANAR_CHUNKY | value::PLANAR_SEPARATE) {
        return Err(parse_fail(format!(
            "PlanarConfiguration {} is invalid",
            header.planar
        )));
    }
    let samples = (header.width as u64)
        .checked_mul(header.height as u64)
        .and_then(|n| n.checked_mul(header.bands as u64))
        .ok_or_else(|| parse_fail("image size overflows"))?;
    let bytes = samples
        .checked_mul(u64::from(header.bits / 8))
        .ok_or_else(|| parse_fail("image size overflows"))?;
    let bound = if header.compression == value::COMPRESSION_NONE {
        len
    } else {
        len.saturating_mul(MAX_EXPANSION)
    };
    if bytes > bound {
        return Err(parse_fail(format!(
            "{} x {} x {} samples of {} bits cannot be stored in {len} bytes",
            header.width, header.height, header.bands, header.bits
        )));
    }
    if bytes > MAX_DECODED_BYTES {
        return Err(Failure::Unsupported(format!(
            "image of {bytes} bytes exceeds the limit of {MAX_DECODED_BYTES}"
        )));
    }
    let tiled = dec.get_chunk_type() == tiff::decoder::ChunkType::Tile;
    // A tiled image decodes one whole (padded) tile at a time.
    let mut buffer_bytes = bytes;
    if tiled {
        let tile_w = find_u32(&mut dec, tag::TILE_WIDTH)?.unwrap_or(0);
        let tile_h = find_u32(&mut dec, tag::TILE_LENGTH)?.unwrap_or(0);
        let spp = if header.planar == value::PLANAR_SEPARATE {
            1
        } else {
            header.bands as u64
        };
        let tile_bytes = u64::from(tile_w)
            .checked_mul(u64::from(tile_h))
            .and_then(|n| n.checked_mul(spp * u64::from(header.bits / 8)))
            .ok_or_else(|| parse_fail("tile size overflows"))?;
        if tile_bytes > bound {
            return Err(parse_fail(format!(
                "{tile_w} x {tile_h} tiles cannot be stored in {len} bytes"
            )));
        }
        buffer_bytes = buffer_bytes.max(tile_bytes);
    }
    let mut limits = header_limits(len);
    limits.decoding_buffer_size = usize::try_from(buffer_bytes).unwrap_or(usize::MAX);
    let result = if tiled {
        read_tiled(data, &limits, header)?
    } else {
        let mut dec = dec.with_limits(limits);
        let mut result = DecodingResult::U8(Vec::new());
        dec.read_image_to_buffer(&mut result)
            .map_err(tiff_failure)?;
        result
    };
    let got = result_len(&result);
    if got as u64 != samples {
        return Err(Failure::Unsupported(format!(
            "decoder returned {got} samples for a {} x {} x {} image (photometric interpretation not decodable as plain bands)",
            header.width, header.height, header.bands
        )));
    }
    Ok(result)
}

/// Read a tiled image tile by tile (planes one after the other when
/// band-planar), returning native-endian samples: interleaved for chunky
/// images, plane-major for planar ones.
///
/// `tiff` 0.11's whole-image reader mishandles tiles that extend past the
/// image: for right-padded tiles it skips the padding of each row through a
/// path that fails on LZW streams ("no lzw end code found", image-tiff
/// issue 395), and for the planes after the first it forgets the bottom
/// padding (a panic or rows written into the next plane). Reading each tile
/// whole, with the output row stride set to the full tile row, takes the
/// decoder's plain path; the padding is then dropped here.
fn read_tiled(
    data: &[u8],
    limits: &Limits,
    header: &Header,
) -> std::result::Result<DecodingResult, Failure> {
    /// Work items per thread, to balance uneven tile rows.
    const GROUPS_PER_THREAD: usize = 4;
    let open_one = || -> std::result::Result<Decoder<Cursor<&[u8]>>, Failure> {
        let mut dec = Decoder::new(Cursor::new(data))
            .map_err(tiff_failure)?
            .with_limits(limits.clone());
        dec.seek_to_image(0).map_err(tiff_failure)?;
        Ok(dec)
    };
    let mut dec = open_one()?;
    let tile_w = find_u32(&mut dec, tag::TILE_WIDTH)?.unwrap_or(0) as usize;
    let tile_h = find_u32(&mut dec, tag::TILE_LENGTH)?.unwrap_or(0) as usize;
    if tile_w == 0 || tile_h == 0 {
        return Err(parse_fail("tiled image without a tile size"));
    }
    let (w, h, bands) = (header.width, header.height, header.bands);
    let sb = usize::from(header.bits / 8);
    let planar = header.planar == value::PLANAR_SEPARATE;
    let (planes, spp) = if planar { (bands, 1) } else { (1, bands) };
    let pixel_bytes = spp * sb;
    let tile_row_bytes = tile_w
        .checked_mul(pixel_bytes)
        .ok_or_else(|| parse_fail("tile size overflows"))?;
    let (across, down) = (w.div_ceil(tile_w), h.div_ceil(tile_h));
    // Sizes were checked against the file length by the caller. The output
    // splits into one contiguous slice per (plane, tile row), in file order.
    let out_len = w * h * bands * sb;
    let mut out = vec![0u8; out_len];
    let mut rows: Vec<(usize, &mut [u8])> = Vec::with_capacity(planes * down);
    let mut rest = &mut out[..];
    for index in 0..planes * down {
        let ty = index % down;
        let ch = tile_h.min(h - ty * tile_h);
        let (head, tail) = rest.split_at_mut(ch * w * pixel_bytes);
        rows.push((index, head));
        rest = tail;
    }
    // Small images decode on one thread (opening extra decoders costs more).
    const PARALLEL_MIN_BYTES: usize = 1 << 20;
    let threads = if out_len < PARALLEL_MIN_BYTES {
        1
    } else {
        rayon::current_num_threads().max(1)
    };
    let groups_wanted = if threads == 1 {
        1
    } else {
        threads * GROUPS_PER_THREAD
    };
    let per_group = rows.len().div_ceil(groups_wanted).max(1);
    let mut groups: Vec<Vec<(usize, &mut [u8])>> = Vec::new();
    let mut it = rows.into_iter().peekable();
    while it.peek().is_some() {
        groups.push(it.by_ref().take(per_group).collect());
    }
    let first = std::sync::Mutex::new(Some(dec));
    let results: Vec<std::result::Result<(), Failure>> = groups
        .into_par_iter()
        .map(|group| {
            let reuse = first.lock().ok().and_then(|mut d| d.take());
            let mut dec = match reuse {
                Some(d) => d,
                None => open_one()?,
            };
            let mut tile = DecodingResult::U8(Vec::new());
            for (index, slice) in group {
                let (p, ty) = (index / down, index % down);
                for tx in 0..across {
                    let chunk_index = (p * down + ty) * across + tx;
                    let chunk =
                        u32::try_from(chunk_index).map_err(|_| parse_fail("too many tiles"))?;
                    dec.read_chunk_to_buffer(&mut tile, chunk, tile_row_bytes)
                        .map_err(tiff_failure)?;
                    let buf = tile.as_buffer(0);
                    let bytes = buf.as_bytes();
                    let x0 = tx * tile_w;
                    let run = tile_w.min(w - x0) * pixel_bytes;
                    let ch = slice.len() / (w * pixel_bytes);
                    for r in 0..ch {
                        let src = r * tile_row_bytes;
                        let dst = (r * w + x0) * pixel_bytes;
                        let (Some(from), Some(to)) =
                            (bytes.get(src..src + run), slice.get_mut(dst..dst + run))
                        else {
                            return Err(parse_fail(format!(
                                "tile {chunk_index} is shorter than its size"
                            )));
                        };
                        to.copy_from_slice(from);
                    }
                }
            }
            Ok(())
        })
        .collect();
    for r in results {
        r?;
    }
    bytes_to_result(out, header)
}

/// Native-endian sample bytes as a typed result.
fn bytes_to_result(
    bytes: Vec<u8>,
    header: &Header,
) -> std::result::Result<DecodingResult, Failure> {
    fn cast<const N: usize, T>(b: &[u8], f: fn([u8; N]) -> T) -> Vec<T> {
        b.chunks_exact(N)
            .map(|c| {
                let mut a = [0u8; N];
                a.copy_from_slice(c);
                f(a)
            })
            .collect()
    }
    let b = &bytes[..];
    Ok(match (header.sample_format, header.bits) {
        (value::SAMPLE_FLOAT, 32) => DecodingResult::F32(cast(b, f32::from_ne_bytes)),
        (value::SAMPLE_FLOAT, 64) => DecodingResult::F64(cast(b, f64::from_ne_bytes)),
        (value::SAMPLE_FLOAT, 16) => {
            // Half floats: widen through the bit pattern.
            DecodingResult::F32(cast(b, |a| f16_to_f32(u16::from_ne_bytes(a))))
        }
        (value::SAMPLE_INT, 8) => DecodingResult::I8(cast(b, i8::from_ne_bytes)),
        (value::SAMPLE_INT, 16) => DecodingResult::I16(cast(b, i16::from_ne_bytes)),
        (value::SAMPLE_INT, 32) => DecodingResult::I32(cast(b, i32::from_ne_bytes)),
        (value::SAMPLE_INT, 64) => DecodingResult::I64(cast(b, i64::from_ne_bytes)),
        (_, 8) => DecodingResult::U8(bytes),
        (_, 16) => DecodingResult::U16(cast(b, u16::from_ne_bytes)),
        (_, 32) => DecodingResult::U32(cast(b, u32::from_ne_bytes)),
        (_, 64) => DecodingResult::U64(cast(b, u64::from_ne_bytes)),
        (f, bits) => {
            return Err(Failure::Unsupported(format!(
                "{bits}-bit samples of format {f}"
            )));
        }
    })
}

/// IEEE half to single precision.
fn f16_to_f32(h: u16) -> f32 {
    const EXP_MASK: u16 = 0x7c00;
    const MANT_MASK: u16 = 0x03ff;
    const HALF_BIAS: i32 = 15;
    const MANT_BITS: i32 = 10;
    let sign = if h & 0x8000 != 0 { -1.0f32 } else { 1.0 };
    let exp = i32::from((h & EXP_MASK) >> MANT_BITS);
    let mant = f32::from(h & MANT_MASK);
    let scale = f32::from(1u16 << MANT_BITS);
    match exp {
        0 => sign * mant / scale * 2f32.powi(1 - HALF_BIAS),
        0x1f if mant == 0.0 => sign * f32::INFINITY,
        0x1f => f32::NAN,
        e => sign * (1.0 + mant / scale) * 2f32.powi(e - HALF_BIAS),
    }
}

fn result_len(r: &DecodingResult) -> usize {
    match r {
        DecodingResult::U8(v) => v.len(),
        DecodingResult::U16(v) => v.len(),
        DecodingResult::U32(v) => v.len(),
        DecodingResult::U64(v) => v.len(),
        DecodingResult::F16(v) => v.len(),
        DecodingResult::F32(v) => v.len(),
        DecodingResult::F64(v) => v.len(),
        DecodingResult::I8(v) => v.len(),
        DecodingResult::I16(v) => v.len(),
        DecodingResult::I32(v) => v.len(),
        DecodingResult::I64(v) => v.len(),
    }
}

/// Plane-major samples (all of band 0, then band 1, ...) to interleaved.
fn interleave<T: Copy + Default + Send + Sync>(planes: Vec<T>, bands: usize) -> Vec<T> {
    if bands <= 1 {
        return planes;
    }
    let pixels = planes.len() / bands;
    let mut out = vec![T::default(); planes.len()];
    out.par_chunks_mut(bands).enumerate().for_each(|(p, px)| {
        for (b, slot) in px.iter_mut().enumerate() {
            if let Some(&v) = planes.get(b * pixels + p) {
                *slot = v;
            }
        }
    });
    out
}

fn to_f32(result: DecodingResult) -> Vec<f32> {
    fn conv<T: Copy + Send + Sync>(v: &[T], f: impl Fn(T) -> f32 + Sync + Send) -> Vec<f32> {
        v.par_iter().map(|&x| f(x)).collect()
    }
    match result {
        DecodingResult::F32(v) => v,
        DecodingResult::U8(v) => conv(&v, f32::from),
        DecodingResult::U16(v) => conv(&v, f32::from),
        DecodingResult::U32(v) => conv(&v, |x| x as f32),
        DecodingResult::U64(v) => conv(&v, |x| x as f32),
        DecodingResult::F16(v) => conv(&v, f32::from),
        DecodingResult::F64(v) => conv(&v, |x| x as f32),
        DecodingResult::I8(v) => conv(&v, f32::from),
        DecodingResult::I16(v) => conv(&v, f32::from),
        DecodingResult::I32(v) => conv(&v, |x| x as f32),
        DecodingResult::I64(v) => conv(&v, |x| x as f32),
    }
}

fn raster_from<T>(header: Header, data: Vec<T>) -> Raster<T> {
    Raster {
        width: header.width,
        height: header.height,
        bands: header.bands,
        data,
        geo: header.georef.geo,
        crs: header.georef.crs,
        nodata: header.georef.nodata,
    }
}

pub(crate) fn decode_f32(data: &[u8]) -> std::result::Result<Raster<f32>, Failure> {
    let (dec, header) = open(Cursor::new(data), data.len() as u64)?;
    let result = decode_samples(dec, &header, data)?;
    let mut data = to_f32(result);
    if header.planar == value::PLANAR_SEPARATE {
        data = interleave(data, header.bands);
    }
    if let Some(k) = header.georef.vertical_to_metres {
        // Heights declared in feet: metres, nodata left as it is.
        let nodata = header.georef.nodata;
        for v in &mut data {
            if v.is_finite() && nodata.is_none_or(|n| f64::from(*v) != n) {
                *v = (f64::from(*v) * k) as f32;
            }
        }
    }
    Ok(raster_from(header, data))
}

pub(crate) fn decode_u8(data: &[u8]) -> std::result::Result<Raster<u8>, Failure> {
    let (dec, header) = open(Cursor::new(data), data.len() as u64)?;
    let is_u8 = header.bits == 8
        && matches!(
            header.sample_format,
            value::SAMPLE_UINT | value::SAMPLE_VOID
        );
    if !is_u8 {
        return Err(Failure::Unsupported(format!(
            "{} samples where 8-bit unsigned were asked for (read as f32 instead)",
            header.sample_type()
        )));
    }
    let DecodingResult::U8(mut samples) = decode_samples(dec, &header, data)? else {
        return Err(Failure::Unsupported(
            "decoder did not return 8-bit samples".to_string(),
        ));
    };
    if header.planar == value::PLANAR_SEPARATE {
        samples = interleave(samples, header.bands);
    }
    Ok(raster_from(header, samples))
}

// ------------------------------------------------------------- writing ----

/// Compression of a written GeoTIFF.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Compression {
    /// Uncompressed.
    None,
    /// Deflate (zlib; TIFF compression 8), the usual choice for DSMs.
    #[default]
    Deflate,
    /// LZW (TIFF compression 5).
    Lzw,
    /// PackBits run-length coding (TIFF compression 32773).
    PackBits,
}

impl Compression {
    fn code(self) -> u16 {
        match self {
            Self::None => value::COMPRESSION_NONE,
            Self::Deflate => value::COMPRESSION_DEFLATE,
            Self::Lzw => value::COMPRESSION_LZW,
            Self::PackBits => value::COMPRESSION_PACKBITS,
        }
    }

    fn compress(self, bytes: Vec<u8>) -> std::io::Result<Vec<u8>> {
        if self == Self::None {
            return Ok(bytes);
        }
        let mut out = Vec::with_capacity(bytes.len() / 2);
        match self {
            Self::None => {}
            Self::Deflate => {
                Deflate::with_level(DeflateLevel::Balanced).write_to(&mut out, &bytes)?;
            }
            Self::Lzw => {
                Lzw.write_to(&mut out, &bytes)?;
            }
            Self::PackBits => {
                Packbits.write_to(&mut out, &bytes)?;
            }
        }
        Ok(out)
    }
}

/// How to write a GeoTIFF.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WriteOptions {
    /// The compression.
    pub compression: Compression,
    /// Apply the TIFF predictor before compressing (floating-point predictor
    /// for `f32`, horizontal differencing for `u8`); ignored when
    /// uncompressed.
    pub predictor: bool,
    /// Square tiles of this side (a multiple of 16), or strips when `None`.
    pub tile_size: Option<u32>,
    /// Store each band as its own plane (`PlanarConfiguration` 2) instead of
    /// interleaved pixels.
    pub planar: bool,
}

impl Default for WriteOptions {
    /// Deflate with predictor, 256 x 256 tiles, interleaved bands.
    fn default() -> Self {
        const DEFAULT_TILE: u32 = 256;
        Self {
            compression: Compression::Deflate,
            predictor: true,
            tile_size: Some(DEFAULT_TILE),
            planar: false,
        }
    }
}

/// A sample type the GeoTIFF writer stores.
pub trait TiffSample: Copy + Send + Sync + private::Sealed {
    /// Bits per sample.
    const BITS: u16;
    /// TIFF `SampleFormat` value.
    const FORMAT: u16;
    /// TIFF predictor used for this type.
    const PREDICTOR: u16;
    /// Append the sample in native byte order (the writer's byte order).
    fn put(self, out: &mut Vec<u8>);
}

mod private {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for u8 {}
}

impl TiffSample for f32 {
    const BITS: u16 = 32;
    const FORMAT: u16 = value::SAMPLE_FLOAT;
    const PREDICTOR: u16 = value::PREDICTOR_FLOATING_POINT;
    fn put(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_ne_bytes());
    }
}

impl TiffSample for u8 {
    const BITS: u16 = 8;
    const FORMAT: u16 = value::SAMPLE_UINT;
    const PREDICTOR: u16 = value::PREDICTOR_HORIZONTAL;
    fn put(self, out: &mut Vec<u8>) {
        out.push(self);
    }
}

/// Encode an `f32` raster (any band count) as a GeoTIFF in memory. Bands
/// are written as grey + unspecified extra samples.
pub fn encode_f32(raster: &Raster<f32>, options: &WriteOptions) -> Result<Vec<u8>> {
    encode(raster, options)
}

/// Encode a `u8` raster as a GeoTIFF in memory; 3 and 4 bands are written
/// as RGB and RGB + alpha, other counts as grey + extra samples.
pub fn encode_u8(raster: &Raster<u8>, options: &WriteOptions) -> Result<Vec<u8>> {
    encode(raster, options)
}

/// Write an `f32` raster as a GeoTIFF file (atomically).
pub fn write_f32(path: &Path, raster: &Raster<f32>, options: &WriteOptions) -> Result<()> {
    let bytes = encode_f32(raster, options)?;
    skyloc_core::fsutil::write_bytes_atomic(path, &bytes)
}

/// Write a `u8` raster as a GeoTIFF file (atomically).
pub fn write_u8(path: &Path, raster: &Raster<u8>, options: &WriteOptions) -> Result<()> {
    let bytes = encode_u8(raster, options)?;
    skyloc_core::fsutil::write_bytes_atomic(path, &bytes)
}

/// The chunk grid of a written image.
#[derive(Debug, Clone, Copy)]
struct Layout {
    /// Chunk width and height in pixels (strips: full width).
    chunk_w: usize,
    chunk_h: usize,
    across: usize,
    down: usize,
    tiled: bool,
}

impl Layout {
    fn new<T>(raster: &Raster<T>, options: &WriteOptions, sample_bytes: usize) -> Result<Self> {
        match options.tile_size {
            Some(t) => {
                if t == 0 || t % TILE_MULTIPLE != 0 {
                    return Err(Error::invalid(format!(
                        "tile size {t} is not a positive multiple of {TILE_MULTIPLE}"
                    )));
                }
                let t = t as usize;
                Ok(Self {
                    chunk_w: t,
                    chunk_h: t,
                    across: raster.width.div_ceil(t),
                    down: raster.height.div_ceil(t),
                    tiled: true,
                })
            }
            None => {
                let row_bytes =
                    raster.width * sample_bytes * if options.planar { 1 } else { raster.bands };
                let rows = (STRIP_TARGET_BYTES / row_bytes.max(1)).clamp(1, raster.height);
                Ok(Self {
                    chunk_w: raster.width,
                    chunk_h: rows,
                    across: 1,
                    down: raster.height.div_ceil(rows),
                    tiled: false,
                })
            }
        }
    }
}

/// Raw bytes of one chunk (tile or strip) of one plane (`band = Some(b)`)
/// or of all bands interleaved (`None`), predicted when asked.
fn chunk_bytes<T: TiffSample + Default>(
    raster: &Raster<T>,
    layout: &Layout,
    index: usize,
    band: Option<usize>,
    predict: bool,
) -> Vec<u8> {
    let (cx, cy) = (index % layout.across, index / layout.across);
    let (x0, y0) = (cx * layout.chunk_w, cy * layout.chunk_h);
    // Strips end at the last image row; tiles are always full size.
    let rows = if layout.tiled {
        layout.chunk_h
    } else {
        layout.chunk_h.min(raster.height - y0)
    };
    let spp = if band.is_some() { 1 } else { raster.bands };
    let sample_bytes = usize::from(T::BITS / 8);
    let row_samples = layout.chunk_w * spp;
    let mut out = Vec::with_capacity(rows * row_samples * sample_bytes);
    let mut row_buf = Vec::with_capacity(row_samples * sample_bytes);
    for r in 0..rows {
        row_buf.clear();
        let y = y0 + r;
        for c in 0..layout.chunk_w {
            let x = x0 + c;
            let inside = x < raster.width && y < raster.height;
            for s in 0..spp {
                let b = band.unwrap_or(s);
                let v = if inside {
                    raster.get(x, y, b).unwrap_or_default()
                } else {
                    T::default()
                };
                v.put(&mut row_buf);
            }
        }
        if predict {
            predict_row::<T>(&mut row_buf, spp);
        }
        out.extend_from_slice(&row_buf);
    }
    out
}

/// Apply the TIFF predictor of `T` to one row of native-order samples.
fn predict_row<T: TiffSample>(row: &mut Vec<u8>, spp: usize) {
    if T::PREDICTOR == value::PREDICTOR_FLOATING_POINT {
        // Byte planes, most significant byte first, then byte differences.
        const F32_BYTES: usize = 4;
        let n = row.len() / F32_BYTES;
        let mut planes = vec![0u8; row.len()];
        for (i, sample) in row.chunks_exact(F32_BYTES).enumerate() {
            let mut word = [0u8; F32_BYTES];
            word.copy_from_slice(sample);
            let be = u32::from_ne_bytes(word).to_be_bytes();
            for (k, &byte) in be.iter().enumerate() {
                if let Some(slot) = planes.get_mut(k * n + i) {
                    *slot = byte;
                }
            }
        }
        *row = planes;
    }
    for i in (spp..row.len()).rev() {
        let prev = row.get(i - spp).copied().unwrap_or(0);
        if let Some(v) = row.get_mut(i) {
            *v = v.wrapping_sub(prev);
        }
    }
}

fn encode<T: TiffSample + Default>(raster: &Raster<T>, options: &WriteOptions) -> Result<Vec<u8>> {
    let (w, h, bands) = (raster.width, raster.height, raster.bands);
    if w == 0 || h == 0 || bands == 0 {
        return Err(Error::invalid(format!(
            "cannot write an empty raster ({w} x {h}, {bands} bands)"
        )));
    }
    let expected = w
        .checked_mul(h)
        .and_then(|n| n.checked_mul(bands))
        .ok_or_else(|| Error::invalid("raster size overflows"))?;
    if raster.data.len() != expected {
        return Err(Error::invalid(format!(
            "raster of {w} x {h} x {bands} holds {} samples",
            raster.data.len()
        )));
    }
    let width = u32::try_from(w).map_err(|_| Error::invalid("raster too wide for TIFF"))?;
    let height = u32::try_from(h).map_err(|_| Error::invalid("raster too tall for TIFF"))?;
    let spp = u16::try_from(bands).map_err(|_| Error::invalid("too many bands for TIFF"))?;
    let sample_bytes = usize::from(T::BITS / 8);
    let layout = Layout::new(raster, options, sample_bytes)?;
    let predict = options.predictor && options.compression != Compression::None;
    let planes = if options.planar { bands } else { 1 };
    let per_plane = layout.across * layout.down;
    let chunks: Vec<Vec<u8>> = (0..per_plane * planes)
        .into_par_iter()
        .map(|i| {
            let band = options.planar.then_some(i / per_plane);
            let raw = chunk_bytes(raster, &layout, i % per_plane, band, predict);
            options.compression.compress(raw)
        })
        .collect::<std::io::Result<_>>()
        .map_err(|e| Error::invalid(format!("compression failed: {e}")))?;
    let total: u64 = chunks.iter().map(|c| c.len() as u64).sum();
    let fields = Fields::new(raster, options, &layout, predict, width, height, spp);
    let mut cursor = Cursor::new(Vec::with_capacity(usize::try_from(total).unwrap_or(0)));
    let written = if total < CLASSIC_TIFF_MAX_BYTES {
        write_tiff::<_, TiffKindStandard>(&mut cursor, &fields, &chunks, |dir, t, offs| {
            let v: Vec<u32> = offs
                .iter()
                .map(|&o| u32::try_from(o))
                .collect::<std::result::Result<_, _>>()?;
            dir.write_tag(t, &v[..])
        })
    } else {
        write_tiff::<_, TiffKindBig>(&mut cursor, &fields, &chunks, |dir, t, offs| {
            dir.write_tag(t, offs)
        })
    };
    written.map_err(|e| Error::invalid(format!("TIFF encoding failed: {e}")))?;
    Ok(cursor.into_inner())
}

/// The tag values of a written image.
#[derive(Debug, Clone)]
struct Fields {
    width: u32,
    height: u32,
    bits: Vec<u16>,
    formats: Vec<u16>,
    extra: Vec<u16>,
    photometric: u16,
    spp: u16,
    compression: u16,
    planar: u16,
    predictor: Option<u16>,
    layout: Layout,
    pixel_scale: Option<[f64; 3]>,
    tiepoint: Option<[f64; 6]>,
    transformation: Option<[f64; 16]>,
    key_directory: Option<Vec<u16>>,
    ascii_params: Option<String>,
    nodata: Option<String>,
}

impl Fields {
    fn new<T: TiffSample>(
        raster: &Raster<T>,
        options: &WriteOptions,
        layout: &Layout,
        predict: bool,
        width: u32,
        height: u32,
        spp: u16,
    ) -> Self {
        const RGB_BANDS: u16 = 3;
        const RGBA_BANDS: u16 = 4;
        let rgb = T::FORMAT == value::SAMPLE_UINT && (spp == RGB_BANDS || spp == RGBA_BANDS);
        let (photometric, extra) = if rgb {
            let extra = if spp == RGBA_BANDS {
                vec![value::EXTRA_UNASSOCIATED_ALPHA]
            } else {
                vec![]
            };
            (value::PHOTOMETRIC_RGB, extra)
        } else {
            (
                value::PHOTOMETRIC_MIN_IS_BLACK,
                vec![value::EXTRA_UNSPECIFIED; usize::from(spp - 1)],
            )
        };
        let (mut pixel_scale, mut tiepoint, mut transformation) = (None, None, None);
        if let Some(g) = &raster.geo {
            let [x0, a, b, y0, c, d] = g.coeffs;
            if b == 0.0 && c == 0.0 {
                pixel_scale = Some([a, -d, 0.0]);
                tiepoint = Some([0.0, 0.0, 0.0, x0, y0, 0.0]);
            } else {
                transformation = Some([
                    a, b, 0.0, x0, c, d, 0.0, y0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0,
                ]);
            }
        }
        let (key_directory, ascii_params) = geokeys_for(raster.geo.is_some(), raster.crs.as_ref());
        Self {
            width,
            height,
            bits: vec![T::BITS; usize::from(spp)],
            formats: vec![T::FORMAT; usize::from(spp)],
            extra,
            photometric,
            spp,
            compression: options.compression.code(),
            planar: if options.planar {
                value::PLANAR_SEPARATE
            } else {
                value::PLANAR_CHUNKY
            },
            predictor: predict.then_some(T::PREDICTOR),
            layout: *layout,
            pixel_scale,
            tiepoint,
            transformation,
            key_directory,
            ascii_params,
            nodata: raster.nodata.map(format_nodata),
        }
    }
}

/// GDAL's spelling of a nodata value.
fn format_nodata(v: f64) -> String {
    if v.is_nan() {
        "nan".to_string()
    } else if v.is_infinite() {
        if v > 0.0 { "inf" } else { "-inf" }.to_string()
    } else {
        format!("{v}")
    }
}

/// Whether an EPSG code names a geographic (lat/lon) CRS: the 4000-4999
/// block, by EPSG's numbering convention.
fn is_geographic_epsg(code: u32) -> bool {
    const GEOGRAPHIC_BLOCK: std::ops::RangeInclusive<u32> = 4000..=4999;
    GEOGRAPHIC_BLOCK.contains(&code)
}

/// The GeoKey directory and ASCII params describing `crs`.
fn geokeys_for(has_geo: bool, crs: Option<&Crs>) -> (Option<Vec<u16>>, Option<String>) {
    let crs = crs.filter(|c| !c.is_empty());
    if !has_geo && crs.is_none() {
        return (None, None);
    }
    let mut keys: Vec<[u16; 4]> = Vec::new();
    let mut ascii = String::new();
    let wkt = crs.and_then(|c| c.wkt.as_deref()).filter(|w| !w.is_empty());
    let epsg = crs.and_then(|c| c.epsg).and_then(|e| u16::try_from(e).ok());
    let geographic = match (wkt, epsg) {
        (Some(w), _) => {
            let head = w.trim_start();
            ["GEOGCS", "GEOGCRS", "GEODCRS", "GEOGRAPHICCRS"]
                .iter()
                .any(|p| head.starts_with(p))
        }
        (None, Some(code)) => is_geographic_epsg(u32::from(code)),
        (None, None) => false,
    };
    if crs.is_some() {
        let model = if geographic {
            geokey::MODEL_GEOGRAPHIC
        } else {
            geokey::MODEL_PROJECTED
        };
        keys.push([geokey::MODEL_TYPE, 0, 1, model]);
    }
    keys.push([geokey::RASTER_TYPE, 0, 1, geokey::RASTER_PIXEL_IS_AREA]);
    if let Some(w) = wkt {
        let text: String = format!("{ESRI_PE_PREFIX}{w}")
            .chars()
            .map(|c| {
                if c.is_ascii() && c != '\0' && c != '|' {
                    c
                } else {
                    '?'
                }
            })
            .collect();
        if let Ok(n) = u16::try_from(text.len() + 1) {
            keys.push([geokey::CITATION, tag::GEO_ASCII_PARAMS, n, 0]);
            ascii.push_str(&text);
            ascii.push('|');
        }
    }
    if let Some(code) = epsg {
        let id = if geographic {
            geokey::GEOGRAPHIC_TYPE
        } else {
            geokey::PROJECTED_CS_TYPE
        };
        keys.push([id, 0, 1, code]);
    }
    keys.sort_by_key(|k| k[0]);
    let mut dir = vec![
        geokey::DIRECTORY_VERSION,
        geokey::KEY_REVISION,
        geokey::MINOR_REVISION,
        keys.len() as u16,
    ];
    dir.extend(keys.iter().flatten());
    (Some(dir), (!ascii.is_empty()).then_some(ascii))
}

type OffsetWriter<W, K> = fn(&mut DirectoryEncoder<'_, W, K>, Tag, &[u64]) -> TiffResult<()>;

fn write_tiff<W: Write + Seek, K: TiffKind>(
    sink: W,
    f: &Fields,
    chunks: &[Vec<u8>],
    write_offsets: OffsetWriter<W, K>,
) -> TiffResult<()> {
    let t = Tag::from_u16_exhaustive;
    let mut enc = TiffEncoder::<W, K>::new_generic(sink)?;
    let mut dir = enc.image_directory()?;
    let mut offsets = Vec::with_capacity(chunks.len());
    let mut counts = Vec::with_capacity(chunks.len());
    for c in chunks {
        offsets.push(dir.write_data(&c[..])?);
        counts.push(c.len() as u64);
    }
    dir.write_tag(t(tag::IMAGE_WIDTH), f.width)?;
    dir.write_tag(t(tag::IMAGE_LENGTH), f.height)?;
    dir.write_tag(t(tag::BITS_PER_SAMPLE), &f.bits[..])?;
    dir.write_tag(t(tag::COMPRESSION), f.compression)?;
    dir.write_tag(t(tag::PHOTOMETRIC), f.photometric)?;
    dir.write_tag(t(tag::SAMPLES_PER_PIXEL), f.spp)?;
    dir.write_tag(t(tag::PLANAR_CONFIGURATION), f.planar)?;
    dir.write_tag(t(tag::SAMPLE_FORMAT), &f.formats[..])?;
    if !f.extra.is_empty() {
        dir.write_tag(t(tag::EXTRA_SAMPLES), &f.extra[..])?;
    }
    if let Some(p) = f.predictor {
        dir.write_tag(t(tag::PREDICTOR), p)?;
    }
    let chunk_w = u32::try_from(f.layout.chunk_w)?;
    let chunk_h = u32::try_from(f.layout.chunk_h)?;
    if f.layout.tiled {
        dir.write_tag(t(tag::TILE_WIDTH), chunk_w)?;
        dir.write_tag(t(tag::TILE_LENGTH), chunk_h)?;
        write_offsets(&mut dir, t(tag::TILE_OFFSETS), &offsets)?;
        write_offsets(&mut dir, t(tag::TILE_BYTE_COUNTS), &counts)?;
    } else {
        dir.write_tag(t(tag::ROWS_PER_STRIP), chunk_h)?;
        write_offsets(&mut dir, t(tag::STRIP_OFFSETS), &offsets)?;
        write_offsets(&mut dir, t(tag::STRIP_BYTE_COUNTS), &counts)?;
    }
    if let Some(s) = &f.pixel_scale {
        dir.write_tag(t(tag::MODEL_PIXEL_SCALE), &s[..])?;
    }
    if let Some(tp) = &f.tiepoint {
        dir.write_tag(t(tag::MODEL_TIEPOINT), &tp[..])?;
    }
    if let Some(m) = &f.transformation {
        dir.write_tag(t(tag::MODEL_TRANSFORMATION), &m[..])?;
    }
    if let Some(k) = &f.key_directory {
        dir.write_tag(t(tag::GEO_KEY_DIRECTORY), &k[..])?;
    }
    if let Some(a) = &f.ascii_params {
        dir.write_tag(t(tag::GEO_ASCII_PARAMS), a.as_str())?;
    }
    if let Some(n) = &f.nodata {
        dir.write_tag(t(tag::GDAL_NODATA), n.as_str())?;
    }
    dir.finish()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use skyloc_core::testing::shared_data;

    use skyloc_core::testing::fuzz_cases;

    /// A `w` x `h` x `bands` raster with varied values, a NaN and nodata.
    fn sample_f32(w: usize, h: usize, bands: usize) -> Raster<f32> {
        let data = (0..w * h * bands)
            .map(|i| match i {
                3 => f32::NAN,
                5 => -9999.0,
                _ => 180.0 + (i as f32 * 0.37).sin() * 12.5 + i as f32 * 1e-3,
            })
            .collect();
        let mut r = Raster::new(w, h, bands, data).unwrap();
        r.geo = Some(GeoTransform::north_up(
            576668.3651221254,
            5188205.85293994,
            0.4337494238428024,
            0.4128808660854428,
        ));
        r.crs = Some(Crs::from_epsg(32615));
        r.nodata = Some(-9999.0);
        r
    }

    fn same_bits(a: &[f32], b: &[f32]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    }

    fn all_options() -> Vec<WriteOptions> {
        let mut out = Vec::new();
        for compression in [
            Compression::None,
            Compression::Deflate,
            Compression::Lzw,
            Compression::PackBits,
        ] {
            for predictor in [false, true] {
                for tile_size in [None, Some(16), Some(256)] {
                    for planar in [false, true] {
                        out.push(WriteOptions {
                            compression,
                            predictor,
                            tile_size,
                            planar,
                        });
                    }
                }
            }
        }
        out
    }

    #[test]
    fn f32_round_trip_all_layouts() {
        for bands in [1, 3] {
            // 37 x 23 is not a multiple of the 16-pixel tiles: edge tiles are padded.
            let r = sample_f32(37, 23, bands);
            for opts in all_options() {
                let bytes = encode_f32(&r, &opts).unwrap();
                let back = read_bytes_f32(&bytes).unwrap_or_else(|e| panic!("{opts:?}: {e}"));
                assert_eq!(
                    (back.width, back.height, back.bands),
                    (37, 23, bands),
                    "{opts:?}"
                );
                assert!(same_bits(&back.data, &r.data), "{opts:?}");
                assert_eq!(back.geo, r.geo, "{opts:?}");
                assert_eq!(back.crs, r.crs, "{opts:?}");
                assert_eq!(back.nodata, r.nodata, "{opts:?}");
                let info = read_info_bytes(&bytes).unwrap();
                assert_eq!(info.sample_type, "f32");
                assert_eq!(info.bands, bands);
            }
        }
    }

    #[test]
    fn u8_round_trip_all_layouts() {
        for bands in [1, 2, 3, 4] {
            let data = (0..29 * 17 * bands).map(|i| (i * 7 % 251) as u8).collect();
            let mut r = Raster::new(29, 17, bands, data).unwrap();
            r.geo = Some(GeoTransform::north_up(-120.5, 45.25, 1e-4, 1e-4));
            r.crs = Some(Crs::from_epsg(4326));
            for opts in all_options() {
                let bytes = encode_u8(&r, &opts).unwrap();
                let back =
                    read_bytes_u8(&bytes).unwrap_or_else(|e| panic!("{bands} {opts:?}: {e}"));
                assert_eq!(back, r, "{bands} bands, {opts:?}");
                let as_f32 = read_bytes_f32(&bytes).unwrap();
                assert!(
                    as_f32
                        .data
                        .iter()
                        .zip(&r.data)
                        .all(|(&a, &b)| a == f32::from(b))
                );
            }
        }
    }

    #[test]
    fn compression_is_effective_and_tagged() {
        // A smooth DSM-like surface compresses well with the predictor.
        let w = 300;
        let data = (0..w * w)
            .map(|i| 200.0 + ((i % w) as f32 * 0.01).sin() + (i / w) as f32 * 0.01)
            .collect();
        let r = Raster::new(w, w, 1, data).unwrap();
        let raw = encode_f32(
            &r,
            &WriteOptions {
                compression: Compression::None,
                ..WriteOptions::default()
            },
        )
        .unwrap();
        let plain = encode_f32(
            &r,
            &WriteOptions {
                predictor: false,
                ..WriteOptions::default()
            },
        )
        .unwrap();
        let predicted = encode_f32(&r, &WriteOptions::default()).unwrap();
        assert!(raw.len() > w * w * 4);
        assert!(
            predicted.len() < plain.len(),
            "{} vs {}",
            predicted.len(),
            plain.len()
        );
        assert!(
            predicted.len() < raw.len() / 2,
            "{} vs {}",
            predicted.len(),
            raw.len()
        );
        // The tiled + Deflate + predictor file really is that.
        let mut dec = Decoder::new(Cursor::new(&predicted[..])).unwrap();
        assert_eq!(
            find_u16(&mut dec, tag::COMPRESSION).unwrap(),
            Some(value::COMPRESSION_DEFLATE)
        );
        assert_eq!(
            find_u16(&mut dec, tag::PREDICTOR).unwrap(),
            Some(value::PREDICTOR_FLOATING_POINT)
        );
        assert_eq!(find_u16(&mut dec, tag::TILE_WIDTH).unwrap(), Some(256));
        assert_eq!(dec.get_chunk_type(), tiff::decoder::ChunkType::Tile);
        assert_eq!(read_bytes_f32(&predicted).unwrap().data, r.data);
    }

    #[test]
    fn rotated_transform_and_wkt_crs_round_trip() {
        let mut r = sample_f32(5, 4, 2);
        r.geo = Some(GeoTransform {
            coeffs: [1000.0, 0.8, 0.6, 2000.0, 0.6, -0.8],
        });
        let wkt = r#"PROJCS["NAD_1983_HARN_Lambert_Conformal_Conic",GEOGCS["GCS_North_American_1983_HARN",DATUM["NAD83_High_Accuracy_Regional_Network",SPHEROID["GRS_1980",6378137,298.257222101]]],PROJECTION["Lambert_Conformal_Conic_2SP"],UNIT["Foot",0.3048]]"#;
        r.crs = Some(Crs::from_wkt(wkt));
        r.nodata = Some(f64::NAN);
        let bytes = encode_f32(&r, &WriteOptions::default()).unwrap();
        let back = read_bytes_f32(&bytes).unwrap();
        assert_eq!(back.geo, r.geo);
        assert_eq!(back.crs, r.crs);
        assert_eq!(
            back.crs.as_ref().unwrap().name(),
            Some("NAD_1983_HARN_Lambert_Conformal_Conic")
        );
        assert!(back.nodata.unwrap().is_nan());
        assert!(same_bits(&back.data, &r.data));
        // A geographic EPSG code goes to GeographicTypeGeoKey.
        r.crs = Some(Crs::from_epsg(4326));
        let bytes = encode_f32(&r, &WriteOptions::default()).unwrap();
        let mut dec = Decoder::new(Cursor::new(&bytes[..])).unwrap();
        let keys = find_u16_vec(&mut dec, tag::GEO_KEY_DIRECTORY)
            .unwrap()
            .unwrap();
        let keys = parse_geokeys(&keys, None, None).unwrap();
        assert_eq!(
            key_short(&keys, geokey::MODEL_TYPE),
            Some(geokey::MODEL_GEOGRAPHIC)
        );
        assert_eq!(key_short(&keys, geokey::GEOGRAPHIC_TYPE), Some(4326));
        assert_eq!(read_georeference(&bytes).unwrap().crs, r.crs);
        // No georeference at all: no GeoTIFF tags.
        let plain = Raster::new(2, 2, 1, vec![1.0f32, 2.0, 3.0, 4.0]).unwrap();
        let bytes = encode_f32(&plain, &WriteOptions::default()).unwrap();
        assert_eq!(read_georeference(&bytes).unwrap(), GeoReference::default());
        assert_eq!(read_bytes_f32(&bytes).unwrap(), plain);
    }

    #[test]
    fn writer_rejects_bad_input() {
        let r = sample_f32(4, 4, 1);
        let bad_tile = WriteOptions {
            tile_size: Some(20),
            ..WriteOptions::default()
        };
        assert!(matches!(
            encode_f32(&r, &bad_tile),
            Err(Error::InvalidArgument(_))
        ));
        let mut short = r.clone();
        short.data.pop();
        assert!(encode_f32(&short, &WriteOptions::default()).is_err());
        let empty = Raster::<f32> {
            width: 0,
            height: 0,
            bands: 1,
            data: vec![],
            geo: None,
            crs: None,
            nodata: None,
        };
        assert!(encode_f32(&empty, &WriteOptions::default()).is_err());
    }

    #[test]
    fn write_file_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("dsm.tif");
        let r = sample_f32(40, 30, 1);
        write_f32(&path, &r, &WriteOptions::default()).unwrap();
        let back = crate::raster::read_f32(&path).unwrap();
        assert!(same_bits(&back.data, &r.data));
        assert_eq!((back.geo, back.crs, back.nodata), (r.geo, r.crs, r.nodata));
    }

    /// Other sample types, written with the `tiff` crate's own encoder.
    #[test]
    fn reads_every_sample_type() {
        use tiff::encoder::colortype;
        fn enc<C: colortype::ColorType>(w: u32, h: u32, data: &[C::Inner]) -> Vec<u8>
        where
            [C::Inner]: tiff::encoder::TiffValue,
        {
            let mut c = Cursor::new(Vec::new());
            TiffEncoder::new(&mut c)
                .unwrap()
                .write_image::<C>(w, h, data)
                .unwrap();
            c.into_inner()
        }
        let (w, h) = (7u32, 5u32);
        let n = (w * h) as usize;
        let check = |bytes: Vec<u8>, ty: &str, bands: usize, expect: Vec<f32>| {
            let info = read_info_bytes(&bytes).unwrap();
            assert_eq!((info.sample_type.as_str(), info.bands), (ty, bands));
            let r = read_bytes_f32(&bytes).unwrap();
            assert_eq!((r.width, r.height, r.bands), (7, 5, bands));
            assert_eq!(r.data, expect, "{ty}");
            assert_eq!(r.geo, None);
            if ty != "u8" {
                assert!(
                    read_bytes_u8(&bytes)
                        .unwrap_err()
                        .message
                        .contains("unsupported")
                );
            }
        };
        let u16s: Vec<u16> = (0..n as u16).map(|i| i * 1000).collect();
        check(
            enc::<colortype::Gray16>(w, h, &u16s),
            "u16",
            1,
            u16s.iter().map(|&v| f32::from(v)).collect(),
        );
        let i16s: Vec<i16> = (0..n as i16).map(|i| i * 300 - 5000).collect();
        check(
            enc::<colortype::GrayI16>(w, h, &i16s),
            "i16",
            1,
            i16s.iter().map(|&v| f32::from(v)).collect(),
        );
        let u32s: Vec<u32> = (0..n as u32).map(|i| i * 100_000).collect();
        check(
            enc::<colortype::Gray32>(w, h, &u32s),
            "u32",
            1,
            u32s.iter().map(|&v| v as f32).collect(),
        );
        let i32s: Vec<i32> = (0..n as i32).map(|i| -i * 100_000).collect();
        check(
            enc::<colortype::GrayI32>(w, h, &i32s),
            "i32",
            1,
            i32s.iter().map(|&v| v as f32).collect(),
        );
        let f64s: Vec<f64> = (0..n).map(|i| i as f64 * 0.25 - 3.0).collect();
        check(
            enc::<colortype::Gray64Float>(w, h, &f64s),
            "f64",
            1,
            f64s.iter().map(|&v| v as f32).collect(),
        );
        let i8s: Vec<i8> = (0..n as i8).map(|i| i - 20).collect();
        check(
            enc::<colortype::GrayI8>(w, h, &i8s),
            "i8",
            1,
            i8s.iter().map(|&v| f32::from(v)).collect(),
        );
        let rgb16: Vec<u16> = (0..3 * n as u16).collect();
        check(
            enc::<colortype::RGB16>(w, h, &rgb16),
            "u16",
            3,
            rgb16.iter().map(|&v| f32::from(v)).collect(),
        );
        let rgb8: Vec<u8> = (0..3 * n as u8).collect();
        check(
            enc::<colortype::RGB8>(w, h, &rgb8),
            "u8",
            3,
            rgb8.iter().map(|&v| f32::from(v)).collect(),
        );
        assert_eq!(
            read_bytes_u8(&enc::<colortype::RGB8>(w, h, &rgb8))
                .unwrap()
                .data,
            rgb8
        );
    }

    /// A hand-built TIFF in either byte order: (tag, type, values as u64 or
    /// f64 bit patterns) entries plus one strip of pixel bytes.
    fn hand_tiff(big_endian: bool, entries: &[(u16, u16, Vec<u64>)], pixels: &[u8]) -> Vec<u8> {
        fn put(out: &mut Vec<u8>, be: bool, v: u64, size: usize) {
            let bytes = v.to_le_bytes();
            let mut b = bytes[..size].to_vec();
            if be {
                b.reverse();
            }
            out.extend_from_slice(&b);
        }
        let type_size = |t: u16| match t {
            1 | 2 | 6 | 7 => 1,
            3 | 8 => 2,
            4 | 9 | 11 => 4,
            _ => 8,
        };
        let be = big_endian;
        let mut out = Vec::new();
        out.extend_from_slice(if be { b"MM\0*" } else { b"II*\0" });
        let n = entries.len() + 2;
        let ifd_len = 2 + 12 * n + 4;
        put(&mut out, be, 8, 4);
        let mut extra = Vec::new();
        let data_start = 8 + ifd_len;
        let mut all: Vec<(u16, u16, Vec<u64>)> = entries.to_vec();
        all.push((tag::STRIP_OFFSETS, 4, vec![0]));
        all.push((tag::STRIP_BYTE_COUNTS, 4, vec![pixels.len() as u64]));
        all.sort_by_key(|e| e.0);
        // Pixels go right after the IFD, then the out-of-line values.
        let values_start = data_start + pixels.len();
        put(&mut out, be, n as u64, 2);
        for (t, ty, vals) in &all {
            let size = type_size(*ty);
            let vals: Vec<u64> = if *t == tag::STRIP_OFFSETS {
                vec![data_start as u64]
            } else {
                vals.clone()
            };
            put(&mut out, be, u64::from(*t), 2);
            put(&mut out, be, u64::from(*ty), 2);
            put(&mut out, be, vals.len() as u64, 4);
            let mut field = Vec::new();
            for &v in &vals {
                put(&mut field, be, v, size);
            }
            if field.len() <= 4 {
                field.resize(4, 0);
                out.extend_from_slice(&field);
            } else {
                put(&mut out, be, (values_start + extra.len()) as u64, 4);
                extra.extend_from_slice(&field);
                if extra.len() % 2 == 1 {
                    extra.push(0);
                }
            }
        }
        put(&mut out, be, 0, 4);
        out.extend_from_slice(pixels);
        out.extend_from_slice(&extra);
        out
    }

    fn ascii(s: &str) -> Vec<u64> {
        s.bytes().chain([0]).map(u64::from).collect()
    }

    fn doubles(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn big_endian_pixel_is_point_geotiff() {
        // 3 x 2 u16, big-endian, tie point at the centre of pixel (1, 1).
        let values: [u16; 6] = [1, 2, 3, 400, 500, 65535];
        let pixels: Vec<u8> = values.iter().flat_map(|v| v.to_be_bytes()).collect();
        let keys: Vec<u64> = [
            1, 1, 0, 4, 1024, 0, 1, 1, 1025, 0, 1, 2, 1026, 34737, 9, 0, 3072, 0, 1, 32633,
        ]
        .iter()
        .map(|&k| k as u64)
        .collect();
        let entries = vec![
            (tag::IMAGE_WIDTH, 3, vec![3]),
            (tag::IMAGE_LENGTH, 3, vec![2]),
            (tag::BITS_PER_SAMPLE, 3, vec![16]),
            (tag::COMPRESSION, 3, vec![1]),
            (tag::PHOTOMETRIC, 3, vec![1]),
            (tag::ROWS_PER_STRIP, 3, vec![2]),
            (tag::MODEL_PIXEL_SCALE, 12, doubles(&[10.0, 5.0, 0.0])),
            (
                tag::MODEL_TIEPOINT,
                12,
                doubles(&[1.0, 1.0, 0.0, 500010.0, 4000005.0, 0.0]),
            ),
            (tag::GEO_KEY_DIRECTORY, 3, keys),
            (tag::GEO_ASCII_PARAMS, 2, ascii("UTM 33N |")),
            (tag::GDAL_NODATA, 2, ascii("65535")),
        ];
        for be in [true, false] {
            let px: Vec<u8> = if be {
                pixels.clone()
            } else {
                values.iter().flat_map(|v| v.to_le_bytes()).collect()
            };
            let bytes = hand_tiff(be, &entries, &px);
            let r = read_bytes_f32(&bytes).unwrap_or_else(|e| panic!("be={be}: {e}"));
            assert_eq!(
                r.data,
                values.iter().map(|&v| f32::from(v)).collect::<Vec<_>>()
            );
            // Pixel (1, 1)'s centre is at (500010, 4000005); PixelIsArea
            // corner origin is then (500010 - 1.5*10, 4000005 + 1.5*5).
            assert_eq!(
                r.geo.unwrap().coeffs,
                [499995.0, 10.0, 0.0, 4000012.5, 0.0, -5.0]
            );
            assert_eq!(r.crs, Some(Crs::from_epsg(32633)));
            assert_eq!(r.nodata, Some(65535.0));
            assert!(!r.is_valid(65535.0));
        }
    }

    /// A 2 x 1 float DSM (heights 100 and nodata -9999) whose GeoKeys
    /// declare `vertical` (and, when given, the horizontal `linear`) unit.
    fn dsm_with_units(vertical: u64, linear: Option<u64>) -> Vec<u8> {
        let pixels: Vec<u8> = [100.0f32, -9999.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let mut keys: Vec<u64> = vec![
            1, 1, 0, 0, 1024, 0, 1, 1, 3072, 0, 1, 32615, 4099, 0, 1, vertical,
        ];
        if let Some(l) = linear {
            keys.extend([3076, 0, 1, l]);
        }
        keys[3] = ((keys.len() - 4) / 4) as u64;
        let entries = vec![
            (tag::IMAGE_WIDTH, 3, vec![2]),
            (tag::IMAGE_LENGTH, 3, vec![1]),
            (tag::BITS_PER_SAMPLE, 3, vec![32]),
            (tag::COMPRESSION, 3, vec![1]),
            (tag::PHOTOMETRIC, 3, vec![1]),
            (tag::ROWS_PER_STRIP, 3, vec![1]),
            (tag::SAMPLE_FORMAT, 3, vec![3]),
            (tag::MODEL_PIXEL_SCALE, 12, doubles(&[1.0, 1.0, 0.0])),
            (
                tag::MODEL_TIEPOINT,
                12,
                doubles(&[0.0, 0.0, 0.0, 500000.0, 5000000.0, 0.0]),
            ),
            (tag::GEO_KEY_DIRECTORY, 3, keys),
            (tag::GDAL_NODATA, 2, ascii("-9999")),
        ];
        hand_tiff(false, &entries, &pixels)
    }

    #[test]
    fn declared_vertical_units_are_honoured_or_refused() {
        // Feet over a metric CRS: converted to metres; nodata kept.
        let r = read_bytes_f32(&dsm_with_units(9002, None)).unwrap();
        assert_eq!(r.data, vec![30.48, -9999.0]);
        let us = read_bytes_f32(&dsm_with_units(9003, None)).unwrap();
        assert!((f64::from(us.data[0]) - 100.0 * 1200.0 / 3937.0).abs() < 1e-4);
        // Metres, or feet shared with the horizontal unit: as stored.
        assert_eq!(
            read_bytes_f32(&dsm_with_units(9001, None)).unwrap().data[0],
            100.0
        );
        assert_eq!(
            read_bytes_f32(&dsm_with_units(9002, Some(9002)))
                .unwrap()
                .data[0],
            100.0
        );
        // A unit skyloc does not convert (nautical mile): a clear error.
        let e = read_bytes_f32(&dsm_with_units(9030, None))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("VerticalUnitsGeoKey") && e.contains("9030"),
            "{e}"
        );
    }

    #[test]
    fn geokey_parsing_edge_cases() {
        let base = GeoTags {
            pixel_scale: Some(vec![2.0, 2.0, 0.0]),
            tiepoints: Some(vec![0.0, 0.0, 0.0, 10.0, 20.0, 0.0]),
            ..GeoTags::default()
        };
        // No keys: transform only.
        let g = georef_from_tags(&base).unwrap();
        assert_eq!(g.geo.unwrap().coeffs, [10.0, 2.0, 0.0, 20.0, 0.0, -2.0]);
        assert_eq!(g.crs, None);
        // Keys pointing outside their params are errors, not panics.
        let mut t = base.clone();
        t.key_directory = Some(vec![1, 1, 0, 1, 1026, 34737, 50, 0]);
        t.ascii_params = Some("short|".into());
        assert!(
            georef_from_tags(&t)
                .unwrap_err()
                .message
                .contains("outside GeoAsciiParams")
        );
        t.key_directory = Some(vec![1, 1, 0, 3, 1024, 0, 1, 1]);
        assert!(
            georef_from_tags(&t)
                .unwrap_err()
                .message
                .contains("declares 3 keys")
        );
        t.key_directory = Some(vec![1, 1]);
        assert!(georef_from_tags(&t).is_err());
        // Geographic model with an EPSG code.
        t.key_directory = Some(vec![1, 1, 0, 2, 1024, 0, 1, 2, 2048, 0, 1, 4269]);
        assert_eq!(
            georef_from_tags(&t).unwrap().crs,
            Some(Crs::from_epsg(4269))
        );
        // Projected model with a user-defined PCS: the geographic code is
        // not the CRS; the citation names it.
        t.key_directory = Some(vec![
            1, 1, 0, 4, 1024, 0, 1, 1, 1026, 34737, 12, 0, 2048, 0, 1, 4326, 3072, 0, 1, 32767,
        ]);
        t.ascii_params = Some("My local CS|".into());
        let crs = georef_from_tags(&t).unwrap().crs.unwrap();
        assert_eq!((crs.epsg, crs.name()), (None, Some("My local CS")));
        // ESRI PE string with an authority.
        let wkt = r#"PROJCS["WGS 84 / UTM zone 10N",GEOGCS["WGS 84"],AUTHORITY["EPSG","32610"]]"#;
        let text = format!("ESRI PE String = {wkt}|");
        t.key_directory = Some(vec![1, 1, 0, 1, 1026, 34737, text.len() as u16, 0]);
        t.ascii_params = Some(text);
        let crs = georef_from_tags(&t).unwrap().crs.unwrap();
        assert_eq!((crs.epsg, crs.wkt.as_deref()), (Some(32610), Some(wkt)));
        // Bad transforms.
        let mut t = base.clone();
        t.pixel_scale = Some(vec![0.0, 2.0, 0.0]);
        assert!(
            georef_from_tags(&t)
                .unwrap_err()
                .message
                .contains("degenerate")
        );
        t.pixel_scale = Some(vec![f64::INFINITY, 2.0, 0.0]);
        assert!(georef_from_tags(&t).is_err());
        t.pixel_scale = Some(vec![2.0]);
        assert!(georef_from_tags(&t).is_err());
        // Tie points alone (GCPs) are no georeference.
        t.pixel_scale = None;
        assert_eq!(georef_from_tags(&t).unwrap().geo, None);
        // A bad nodata string is an error; an empty one is none.
        let mut t = base.clone();
        t.nodata = Some("abc".into());
        assert!(georef_from_tags(&t).is_err());
        t.nodata = Some(" ".into());
        assert_eq!(georef_from_tags(&t).unwrap().nodata, None);
        t.nodata = Some("-3.4028234663852886e+38".into());
        assert_eq!(
            georef_from_tags(&t).unwrap().nodata,
            Some(-3.4028234663852886e38)
        );
        // A 4x4 transformation matrix wins over scale + tie point.
        let mut t = base;
        t.transformation = Some(vec![
            1.0, 0.5, 0.0, 7.0, 0.25, -1.0, 0.0, 8.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0,
        ]);
        assert_eq!(
            georef_from_tags(&t).unwrap().geo.unwrap().coeffs,
            [7.0, 1.0, 0.5, 8.0, 0.25, -1.0]
        );
    }

    #[test]
    fn rgb_byte_georeference_from_tags() {
        let Some(p) = shared_data("rasterio/RGB.byte.tif") else {
            return;
        };
        let bytes = std::fs::read(p).unwrap();
        let g = read_georeference(&bytes).unwrap();
        assert_eq!(
            g.geo.unwrap().coeffs,
            [
                101985.0,
                300.0379266750948,
                0.0,
                2826915.0,
                0.0,
                -300.041782729805
            ]
        );
        assert_eq!(g.crs, Some(Crs::from_epsg(32618)));
        assert_eq!(g.nodata, Some(0.0));
        // Rewrite it tiled + compressed and read it back identically.
        let r = read_bytes_u8(&bytes).unwrap();
        for opts in [
            WriteOptions::default(),
            WriteOptions {
                compression: Compression::Lzw,
                planar: true,
                tile_size: Some(128),
                predictor: true,
            },
        ] {
            let again = encode_u8(&r, &opts).unwrap();
            assert!(again.len() < bytes.len());
            assert_eq!(read_bytes_u8(&again).unwrap(), r);
        }
    }

    #[test]
    fn corrupt_inputs_are_errors() {
        let good = encode_f32(
            &sample_f32(20, 12, 2),
            &WriteOptions {
                tile_size: Some(16),
                ..WriteOptions::default()
            },
        )
        .unwrap();
        assert!(read_bytes_f32(&good[..good.len() / 2]).is_err());
        assert!(read_bytes_f32(b"II*\0").is_err());
        assert!(read_bytes_f32(b"not a tiff at all").is_err());
        assert!(read_bytes_f32(&[]).is_err());
        assert!(!is_tiff(b"\x89PNG"));
        assert!(is_tiff(&good));
        // A header claiming far more pixels than the file can hold.
        let entries = vec![
            (tag::IMAGE_WIDTH, 4, vec![60000]),
            (tag::IMAGE_LENGTH, 4, vec![60000]),
            (tag::BITS_PER_SAMPLE, 3, vec![32]),
            (tag::SAMPLE_FORMAT, 3, vec![3]),
            (tag::COMPRESSION, 3, vec![8]),
            (tag::PHOTOMETRIC, 3, vec![1]),
            (tag::ROWS_PER_STRIP, 4, vec![60000]),
        ];
        let bytes = hand_tiff(false, &entries, &[0; 16]);
        let e = read_bytes_f32(&bytes).unwrap_err();
        assert!(e.message.contains("cannot be stored"), "{e}");
        // ... while its header still reads.
        assert_eq!(read_info_bytes(&bytes).unwrap().width, 60000);
    }

    fn mutate(base: &[u8], ops: &[(u8, usize, u32)]) -> Vec<u8> {
        let mut v = base.to_vec();
        for &(kind, pos, val) in ops {
            let len = v.len();
            match kind % 6 {
                0 if len > 0 => v[pos % len] ^= 1 << (val % 8),
                1 if len > 0 => v[pos % len] = val as u8,
                2 => v.truncate(pos % (len + 1)),
                3 => v.insert(pos % (len + 1), val as u8),
                4 if len >= 2 => {
                    // Header-number edit: a 16-bit field (tag, type, count)
                    // set to an interesting value.
                    const SHORTS: [u16; 8] = [0, 1, 2, 3, 12, 0x7fff, 0x8000, 0xffff];
                    let p = (pos % (len - 1)) & !1;
                    let x = SHORTS[val as usize % SHORTS.len()];
                    v[p..p + 2].copy_from_slice(&x.to_le_bytes());
                }
                5 if len >= 4 => {
                    // A 32-bit count or offset set to an interesting value.
                    const LONGS: [u32; 8] =
                        [0, 1, 8, 0xff, 0xffff, 0x7fff_ffff, 0xffff_fffe, 0xffff_ffff];
                    let p = (pos % (len - 3)) & !1;
                    let x = if val & 1 == 0 {
                        LONGS[(val >> 1) as usize % LONGS.len()]
                    } else {
                        val >> 1
                    };
                    v[p..p + 4].copy_from_slice(&x.to_le_bytes());
                }
                _ => {}
            }
        }
        v
    }

    fn fuzz_bases() -> Vec<Vec<u8>> {
        let mut r = sample_f32(20, 12, 2);
        r.crs = Some(Crs::from_wkt(r#"PROJCS["x",AUTHORITY["EPSG","32615"]]"#));
        let mut u = Raster::new(9, 7, 3, (0..9 * 7 * 3).map(|i| i as u8).collect()).unwrap();
        u.geo = Some(GeoTransform {
            coeffs: [1.0, 0.5, 0.1, 2.0, 0.1, -0.5],
        });
        vec![
            encode_f32(
                &r,
                &WriteOptions {
                    tile_size: Some(16),
                    ..WriteOptions::default()
                },
            )
            .unwrap(),
            encode_f32(
                &r,
                &WriteOptions {
                    compression: Compression::None,
                    tile_size: None,
                    predictor: false,
                    planar: true,
                },
            )
            .unwrap(),
            encode_u8(
                &u,
                &WriteOptions {
                    compression: Compression::Lzw,
                    tile_size: None,
                    predictor: true,
                    planar: false,
                },
            )
            .unwrap(),
            encode_u8(
                &u,
                &WriteOptions {
                    compression: Compression::PackBits,
                    tile_size: Some(16),
                    predictor: false,
                    planar: true,
                },
            )
            .unwrap(),
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: fuzz_cases(), ..ProptestConfig::default() })]

        #[test]
        fn fuzz_geotiff_no_panic(
            which in 0usize..4,
            ops in prop::collection::vec((any::<u8>(), any::<usize>(), any::<u32>()), 1..6),
            random in prop::collection::vec(any::<u8>(), 0..600),
            mode in 0u8..8,
        ) {
            thread_local! {
                static BASES: Vec<Vec<u8>> = fuzz_bases();
            }
            let bytes = BASES.with(|b| match mode {
                0 => random.clone(),
                1 => {
                    // Random bytes behind a valid TIFF signature.
                    let mut v = b"II*\0\x08\0\0\0".to_vec();
                    v.extend_from_slice(&random);
                    v
                }
                _ => mutate(&b[which % b.len()], &ops),
            });
            let _ = read_bytes_f32(&bytes);
            let _ = read_bytes_u8(&bytes);
            let _ = read_info_bytes(&bytes);
            let _ = read_georeference(&bytes);
        }
    }
}

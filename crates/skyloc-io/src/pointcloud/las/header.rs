//! The LAS public header block (LAS 1.0-1.4), parsed and validated.

use super::bytes::{Reader, fixed_string};
use crate::{Location, ParseError};

/// The four bytes every LAS file starts with.
pub const SIGNATURE: &[u8; 4] = b"LASF";
/// Size of the public header block of LAS 1.0-1.2.
pub const HEADER_SIZE_1_0: u16 = 227;
/// Size of the public header block of LAS 1.3 (adds the waveform start).
pub const HEADER_SIZE_1_3: u16 = 235;
/// Size of the public header block of LAS 1.4 (adds EVLRs and 64-bit counts).
pub const HEADER_SIZE_1_4: u16 = 375;
/// Size of a variable length record header.
pub const VLR_HEADER_SIZE: u64 = 54;
/// Size of an extended variable length record header (LAS 1.4).
pub const EVLR_HEADER_SIZE: u64 = 60;
/// Highest point data record format defined by LAS 1.4.
pub const MAX_POINT_FORMAT: u8 = 10;
/// Global encoding bit 4: the CRS is given as OGC WKT (LAS 1.4).
pub const GLOBAL_ENCODING_WKT: u16 = 1 << 4;
/// Point format bits 6 and 7: set by LASzip for compressed point data.
pub const POINT_FORMAT_COMPRESSION_BITS: u8 = 0xC0;

/// Minimum point record length of each point data record format 0-10.
const MIN_RECORD_LENGTH: [u16; 11] = [20, 28, 26, 34, 57, 63, 30, 36, 38, 59, 67];

/// The only major LAS version.
const VERSION_MAJOR: u8 = 1;
/// Highest supported minor version.
const MAX_VERSION_MINOR: u8 = 4;

// Byte offsets of the public header fields.
const AT_FILE_SOURCE_ID: usize = 4;
const AT_GLOBAL_ENCODING: usize = 6;
const AT_PROJECT_ID: usize = 8;
const AT_VERSION_MAJOR: usize = 24;
const AT_VERSION_MINOR: usize = 25;
const AT_SYSTEM_ID: usize = 26;
const AT_SOFTWARE: usize = 58;
const AT_CREATION_DAY: usize = 90;
const AT_CREATION_YEAR: usize = 92;
const AT_HEADER_SIZE: usize = 94;
const AT_POINT_OFFSET: usize = 96;
const AT_VLR_COUNT: usize = 100;
const AT_POINT_FORMAT: usize = 104;
const AT_RECORD_LENGTH: usize = 105;
const AT_LEGACY_COUNT: usize = 107;
const AT_LEGACY_BY_RETURN: usize = 111;
const AT_SCALE: usize = 131;
const AT_OFFSET: usize = 155;
const AT_BOUNDS: usize = 179;
const AT_WAVEFORM_START: usize = 227;
const AT_EVLR_START: usize = 235;
const AT_EVLR_COUNT: usize = 243;
const AT_COUNT_1_4: usize = 247;
const AT_BY_RETURN_1_4: usize = 255;
/// Number of per-return counts in a LAS 1.0-1.3 header.
const LEGACY_RETURNS: usize = 5;
/// Number of per-return counts in a LAS 1.4 header.
pub const RETURNS_1_4: usize = 15;
/// Length of the system identifier and generating software fields.
const NAME_LEN: usize = 32;
/// Length of the project GUID.
const GUID_LEN: usize = 16;

/// The public header block of a LAS / LAZ file.
#[derive(Debug, Clone, PartialEq)]
pub struct LasHeader {
    /// LAS major version (always 1).
    pub version_major: u8,
    /// LAS minor version (0-4).
    pub version_minor: u8,
    /// File source ID (flight line, tile; 0 when unassigned).
    pub file_source_id: u16,
    /// Global encoding bits (bit 0: GPS time type, bit 4: WKT CRS, ...).
    pub global_encoding: u16,
    /// Project GUID, as stored.
    pub project_id: [u8; GUID_LEN],
    /// System identifier (the hardware or process that made the data).
    pub system_id: String,
    /// Generating software.
    pub generating_software: String,
    /// File creation day of year (1-366; 0 when unknown).
    pub creation_day: u16,
    /// File creation year (0 when unknown).
    pub creation_year: u16,
    /// Size of this header block in bytes.
    pub header_size: u16,
    /// Byte offset of the first point record (or of the LAZ data).
    pub offset_to_point_data: u32,
    /// Number of variable length records after the header.
    pub vlr_count: u32,
    /// Point data record format 0-10, with the LAZ compression bits removed.
    pub point_format: u8,
    /// True when bit 6 or 7 of the point format byte is set: LASzip
    /// compressed point data.
    pub compressed: bool,
    /// Bytes per point record (the format's minimum plus any extra bytes).
    pub point_record_length: u16,
    /// Number of point records (the 64-bit count of LAS 1.4 when set, else
    /// the legacy 32-bit count).
    pub point_count: u64,
    /// Number of points by return number (5 entries before LAS 1.4, 15 in
    /// 1.4; unused entries are 0).
    pub points_by_return: [u64; RETURNS_1_4],
    /// Scale factors of x, y, z: coordinate = integer * scale + offset.
    pub scale: [f64; 3],
    /// Offsets of x, y, z.
    pub offset: [f64; 3],
    /// Smallest x, y, z as the header states them.
    pub min: [f64; 3],
    /// Largest x, y, z as the header states them.
    pub max: [f64; 3],
    /// Byte offset of the waveform data packet record (LAS 1.3+, else 0).
    pub waveform_start: u64,
    /// Byte offset of the first extended VLR (LAS 1.4, else 0).
    pub evlr_start: u64,
    /// Number of extended VLRs (LAS 1.4, else 0).
    pub evlr_count: u32,
}

impl LasHeader {
    /// True when the global encoding says the CRS is OGC WKT (bit 4).
    pub fn wkt_crs(&self) -> bool {
        self.global_encoding & GLOBAL_ENCODING_WKT != 0
    }

    /// True when the point format carries RGB (formats 2, 3, 5, 7, 8, 10).
    pub fn has_rgb(&self) -> bool {
        matches!(self.point_format, 2 | 3 | 5 | 7 | 8 | 10)
    }

    /// Bytes of point data when uncompressed: count x record length
    /// (`None` on overflow).
    pub fn point_data_len(&self) -> Option<u64> {
        self.point_count
            .checked_mul(u64::from(self.point_record_length))
    }
}

/// The minimum record length of point data record format `format` (0-10).
pub fn min_record_length(format: u8) -> Option<u16> {
    MIN_RECORD_LENGTH.get(usize::from(format)).copied()
}

fn err(at: usize, message: impl Into<String>) -> ParseError {
    ParseError::new(Location::Byte(at as u64), message)
}

/// Parse and validate the public header block of the LAS / LAZ file in
/// `bytes` (the whole file).
///
/// Checks the signature, version (1.0-1.4), header size, that the offset to
/// the point data lies inside the file after the header and leaves room for
/// the announced VLR headers, the point format (0-10) and record length
/// (at least the format's minimum), finite non-zero scales and finite
/// offsets, that the EVLRs lie inside the file and, for uncompressed data,
/// that all point records fit in the file.
pub fn read_header(bytes: &[u8]) -> std::result::Result<LasHeader, ParseError> {
    let min_len = usize::from(HEADER_SIZE_1_0);
    if bytes.len() < min_len {
        return Err(err(
            bytes.len(),
            format!(
                "file too short for a LAS header: {} bytes, need at least {min_len}",
                bytes.len()
            ),
        ));
    }
    let r = Reader::new(bytes);
    if bytes.get(..SIGNATURE.len()) != Some(SIGNATURE.as_slice()) {
        return Err(err(0, "not a LAS file: signature is not `LASF`"));
    }
    let version_major = r.u8(AT_VERSION_MAJOR)?;
    let version_minor = r.u8(AT_VERSION_MINOR)?;
    if version_major != VERSION_MAJOR || version_minor > MAX_VERSION_MINOR {
        return Err(err(
            AT_VERSION_MAJOR,
            format!("unsupported LAS version {version_major}.{version_minor} (supported: 1.0-1.4)"),
        ));
    }
    let header_size = r.u16(AT_HEADER_SIZE)?;
    let required = match version_minor {
        0..=2 => HEADER_SIZE_1_0,
        3 => HEADER_SIZE_1_3,
        _ => HEADER_SIZE_1_4,
    };
    if header_size < required {
        return Err(err(
            AT_HEADER_SIZE,
            format!(
                "header size {header_size} is smaller than the {required} bytes of a LAS \
                 {version_major}.{version_minor} header"
            ),
        ));
    }
    if usize::from(header_size) > bytes.len() {
        return Err(err(
            AT_HEADER_SIZE,
            format!(
                "header size {header_size} exceeds the file size {}",
                bytes.len()
            ),
        ));
    }
    let offset_to_point_data = r.u32(AT_POINT_OFFSET)?;
    if offset_to_point_data < u32::from(header_size) {
        return Err(err(
            AT_POINT_OFFSET,
            format!(
                "offset to point data {offset_to_point_data} lies inside the {header_size}-byte header"
            ),
        ));
    }
    let file_len = bytes.len() as u64;
    if u64::from(offset_to_point_data) > file_len {
        return Err(err(
            AT_POINT_OFFSET,
            format!(
                "offset to point data {offset_to_point_data} is past the end of the file ({file_len} bytes)"
            ),
        ));
    }
    let vlr_count = r.u32(AT_VLR_COUNT)?;
    let vlr_room = u64::from(offset_to_point_data - u32::from(header_size));
    if u64::from(vlr_count) * VLR_HEADER_SIZE > vlr_room {
        return Err(err(
            AT_VLR_COUNT,
            format!(
                "{vlr_count} VLRs need at least {} bytes but only {vlr_room} lie between the header and the point data",
                u64::from(vlr_count) * VLR_HEADER_SIZE
            ),
        ));
    }
    let format_byte = r.u8(AT_POINT_FORMAT)?;
    let compressed = format_byte & POINT_FORMAT_COMPRESSION_BITS != 0;
    let point_format = format_byte & !POINT_FORMAT_COMPRESSION_BITS;
    let Some(min_length) = min_record_length(point_format) else {
        return Err(err(
            AT_POINT_FORMAT,
            format!(
                "unsupported point data format {point_format} (supported: 0-{MAX_POINT_FORMAT})"
            ),
        ));
    };
    let point_record_length = r.u16(AT_RECORD_LENGTH)?;
    if point_record_length < min_length {
        return Err(err(
            AT_RECORD_LENGTH,
            format!(
                "point record length {point_record_length} is less than the {min_length} bytes of point format {point_format}"
            ),
        ));
    }

    let legacy_count = r.u32(AT_LEGACY_COUNT)?;
    let mut points_by_return = [0u64; RETURNS_1_4];
    for (k, slot) in points_by_return.iter_mut().take(LEGACY_RETURNS).enumerate() {
        *slot = u64::from(r.u32(AT_LEGACY_BY_RETURN + 4 * k)?);
    }
    let mut scale = [0.0; 3];
    let mut offset = [0.0; 3];
    let mut min = [0.0; 3];
    let mut max = [0.0; 3];
    for k in 0..3 {
        let at = AT_SCALE + 8 * k;
        scale[k] = r.f64(at)?;
        if !scale[k].is_finite() || scale[k] == 0.0 {
            return Err(err(
                at,
                format!(
                    "scale factor {} of {} is not a finite non-zero number",
                    scale[k],
                    axis(k)
                ),
            ));
        }
        let at = AT_OFFSET + 8 * k;
        offset[k] = r.f64(at)?;
        if !offset[k].is_finite() {
            return Err(err(
                at,
                format!("offset {} of {} is not finite", offset[k], axis(k)),
            ));
        }
        // Bounds are stored max x, min x, max y, min y, max z, min z.
        max[k] = r.f64(AT_BOUNDS + 16 * k)?;
        min[k] = r.f64(AT_BOUNDS + 16 * k + 8)?;
    }

    let mut waveform_start = 0;
    let mut evlr_start = 0;
    let mut evlr_count = 0;
    let mut point_count = u64::from(legacy_count);
    let mut count_at = AT_LEGACY_COUNT;
    if version_minor >= 3 {
        waveform_start = r.u64(AT_WAVEFORM_START)?;
    }
    if version_minor >= 4 {
        evlr_start = r.u64(AT_EVLR_START)?;
        evlr_count = r.u32(AT_EVLR_COUNT)?;
        let count = r.u64(AT_COUNT_1_4)?;
        // Some writers fill only the legacy count; the 64-bit one wins when set.
        if count != 0 {
            point_count = count;
            count_at = AT_COUNT_1_4;
            for (k, slot) in points_by_return.iter_mut().enumerate() {
                *slot = r.u64(AT_BY_RETURN_1_4 + 8 * k)?;
            }
        }
        if evlr_count > 0 {
            if evlr_start < u64::from(offset_to_point_data) {
                return Err(err(
                    AT_EVLR_START,
                    format!(
                        "EVLRs start at byte {evlr_start}, before the point data at {offset_to_point_data}"
                    ),
                ));
            }
            let room = file_len.saturating_sub(evlr_start);
            if evlr_start > file_len || u64::from(evlr_count) * EVLR_HEADER_SIZE > room {
                return Err(err(
                    AT_EVLR_COUNT,
                    format!(
                        "{evlr_count} EVLRs starting at byte {evlr_start} do not fit in the file ({file_len} bytes)"
                    ),
                ));
            }
        }
    }

    let header = LasHeader {
        version_major,
        version_minor,
        file_source_id: r.u16(AT_FILE_SOURCE_ID)?,
        global_encoding: r.u16(AT_GLOBAL_ENCODING)?,
        project_id: r.array::<GUID_LEN>(AT_PROJECT_ID)?,
        system_id: fixed_string(r.slice(AT_SYSTEM_ID, NAME_LEN)?),
        generating_software: fixed_string(r.slice(AT_SOFTWARE, NAME_LEN)?),
        creation_day: r.u16(AT_CREATION_DAY)?,
        creation_year: r.u16(AT_CREATION_YEAR)?,
        header_size,
        offset_to_point_data,
        vlr_count,
        point_format,
        compressed,
        point_record_length,
        point_count,
        points_by_return,
        scale,
        offset,
        min,
        max,
        waveform_start,
        evlr_start,
        evlr_count,
    };

    if !compressed {
        let end = header
            .point_data_len()
            .and_then(|n| n.checked_add(u64::from(offset_to_point_data)));
        let limit = if evlr_count > 0 { evlr_start } else { file_len };
        match end {
            Some(end) if end <= limit => {}
            _ => {
                return Err(err(
                    count_at,
                    format!(
                        "{point_count} points of {point_record_length} bytes from byte {offset_to_point_data} \
                         do not fit in the {} bytes available",
                        limit.saturating_sub(u64::from(offset_to_point_data))
                    ),
                ));
            }
        }
    }
    Ok(header)
}

fn axis(k: usize) -> &'static str {
    ["x", "y", "z"].get(k).copied().unwrap_or("?")
}

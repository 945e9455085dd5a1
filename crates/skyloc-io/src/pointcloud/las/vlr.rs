//! Variable length records (VLRs, and LAS 1.4 extended VLRs) and the
//! coordinate reference system they carry: OGC WKT (LASF_Projection record
//! 2112) or a GeoTIFF GeoKey directory (records 34735 / 34736 / 34737).

use super::bytes::{Reader, fixed_string};
use super::header::{EVLR_HEADER_SIZE, LasHeader, VLR_HEADER_SIZE};
use crate::{Location, ParseError};
use skyloc_core::crs::Crs;

/// User ID of the records that carry the CRS.
pub const USER_PROJECTION: &str = "LASF_Projection";
/// User ID under which libLAS wrote a copy of the WKT (read as a fallback).
pub const USER_LIBLAS: &str = "liblas";
/// User ID of the LASzip record.
pub const USER_LASZIP: &str = "laszip encoded";
/// Record ID of the OGC coordinate system WKT.
pub const RECORD_OGC_WKT: u16 = 2112;
/// Record ID of the GeoTIFF GeoKeyDirectoryTag.
pub const RECORD_GEOKEY_DIRECTORY: u16 = 34735;
/// Record ID of the GeoTIFF GeoDoubleParamsTag.
pub const RECORD_GEO_DOUBLE_PARAMS: u16 = 34736;
/// Record ID of the GeoTIFF GeoAsciiParamsTag.
pub const RECORD_GEO_ASCII_PARAMS: u16 = 34737;
/// Record ID of the LASzip record.
pub const RECORD_LASZIP: u16 = 22204;

/// GeoKey: model type (1 projected, 2 geographic, 3 geocentric).
pub const KEY_MODEL_TYPE: u16 = 1024;
/// GeoKey: geographic CRS code (EPSG).
pub const KEY_GEOGRAPHIC_TYPE: u16 = 2048;
/// GeoKey: projected CRS code (EPSG).
pub const KEY_PROJECTED_CS_TYPE: u16 = 3072;
/// GeoKey value meaning "user-defined" (no EPSG code).
pub const GEOKEY_USER_DEFINED: u16 = 32767;
/// GeoKey location meaning "the value is stored in the entry itself".
const LOCATION_INLINE: u16 = 0;

/// Field offsets inside a VLR / EVLR header.
const AT_USER_ID: usize = 2;
const USER_ID_LEN: usize = 16;
const AT_RECORD_ID: usize = 18;
const AT_RECORD_LEN: usize = 20;
const AT_VLR_DESCRIPTION: usize = 22;
const AT_EVLR_DESCRIPTION: usize = 28;
const DESCRIPTION_LEN: usize = 32;

/// One variable length record; its payload borrows the file bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Vlr<'a> {
    /// User ID (e.g. `LASF_Projection`), NUL padding removed.
    pub user_id: String,
    /// Record ID within the user ID's namespace.
    pub record_id: u16,
    /// Free-text description.
    pub description: String,
    /// The payload.
    pub data: &'a [u8],
    /// Byte offset of the payload in the file.
    pub data_offset: u64,
    /// True for a LAS 1.4 extended VLR (after the point data).
    pub extended: bool,
}

impl Vlr<'_> {
    /// True when this record has the given user and record IDs.
    pub fn is(&self, user_id: &str, record_id: u16) -> bool {
        self.record_id == record_id && self.user_id == user_id
    }
}

/// Parse the VLRs (between the header and the point data) and the LAS 1.4
/// EVLRs of the file `bytes` whose header is `header`.
///
/// Every record must lie inside its region: VLRs before the point data,
/// EVLRs inside the file.
pub fn read_vlrs<'a>(
    bytes: &'a [u8],
    header: &LasHeader,
) -> std::result::Result<Vec<Vlr<'a>>, ParseError> {
    let region_end = u64::from(header.offset_to_point_data);
    let mut pos = u64::from(header.header_size);
    // read_header checked that vlr_count headers fit before the point data.
    let mut out = Vec::with_capacity(header.vlr_count as usize);
    for index in 0..header.vlr_count {
        let (vlr, next) = read_one(bytes, pos, region_end, false, index)?;
        out.push(vlr);
        pos = next;
    }
    if header.evlr_count > 0 {
        let file_end = bytes.len() as u64;
        let mut pos = header.evlr_start;
        for index in 0..header.evlr_count {
            let (vlr, next) = read_one(bytes, pos, file_end, true, index)?;
            out.push(vlr);
            pos = next;
        }
    }
    Ok(out)
}

fn read_one(
    bytes: &[u8],
    pos: u64,
    region_end: u64,
    extended: bool,
    index: u32,
) -> Result<(Vlr<'_>, u64), ParseError> {
    let kind = if extended { "EVLR" } else { "VLR" };
    let head_len = if extended {
        EVLR_HEADER_SIZE
    } else {
        VLR_HEADER_SIZE
    };
    let bad = |message: String| ParseError::new(Location::Byte(pos), message);
    if pos.checked_add(head_len).is_none_or(|end| end > region_end) {
        return Err(bad(format!(
            "{kind} {index} header ({head_len} bytes) does not fit before byte {region_end}"
        )));
    }
    let start =
        usize::try_from(pos).map_err(|_| bad(format!("{kind} {index} offset too large")))?;
    let head = Reader::at(
        bytes
            .get(start..)
            .ok_or_else(|| bad(format!("{kind} {index} starts past the end of the file")))?,
        pos,
    );
    let user_id = fixed_string(head.slice(AT_USER_ID, USER_ID_LEN)?);
    let record_id = head.u16(AT_RECORD_ID)?;
    let (data_len, description) = if extended {
        (
            head.u64(AT_RECORD_LEN)?,
            fixed_string(head.slice(AT_EVLR_DESCRIPTION, DESCRIPTION_LEN)?),
        )
    } else {
        (
            u64::from(head.u16(AT_RECORD_LEN)?),
            fixed_string(head.slice(AT_VLR_DESCRIPTION, DESCRIPTION_LEN)?),
        )
    };
    let data_offset = pos + head_len;
    let end = data_offset
        .checked_add(data_len)
        .filter(|&e| e <= region_end)
        .ok_or_else(|| {
            ParseError::new(
                Location::Byte(pos + AT_RECORD_LEN as u64),
                format!(
                    "{kind} {index} ({user_id:?}, record {record_id}) has {data_len} bytes of data, \
                     which run past byte {region_end}"
                ),
            )
        })?;
    let data = usize::try_from(data_offset)
        .ok()
        .zip(usize::try_from(end).ok())
        .and_then(|(a, b)| bytes.get(a..b))
        .ok_or_else(|| bad(format!("{kind} {index} data lies outside the file")))?;
    Ok((
        Vlr {
            user_id,
            record_id,
            description,
            data,
            data_offset,
            extended,
        },
        end,
    ))
}

/// One entry of a GeoTIFF GeoKey directory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct GeoKey {
    /// The key ID (e.g. 3072 = ProjectedCSTypeGeoKey).
    pub id: u16,
    /// Where the value is: 0 = in `value_offset` itself, 34736 = doubles,
    /// 34737 = ASCII.
    pub location: u16,
    /// Number of values.
    pub count: u16,
    /// The value itself (location 0) or the index of the first value.
    pub value_offset: u16,
}

/// A parsed GeoTIFF GeoKey directory with its double and ASCII parameters.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct GeoKeys {
    /// Directory entries in file order.
    pub keys: Vec<GeoKey>,
    /// GeoDoubleParamsTag values (record 34736).
    pub doubles: Vec<f64>,
    /// GeoAsciiParamsTag text (record 34737), as stored (`|`-separated).
    pub ascii: String,
}

/// GeoKey directory header: version, revision, minor revision, key count.
const GEOKEY_HEADER_WORDS: usize = 4;
/// u16 words per GeoKey entry.
const GEOKEY_ENTRY_WORDS: usize = 4;
/// The only defined KeyDirectoryVersion.
const GEOKEY_DIRECTORY_VERSION: u16 = 1;

impl GeoKeys {
    /// Parse a GeoKey directory payload (`directory`, record 34735) with its
    /// optional double (34736) and ASCII (34737) payloads. `at` is the file
    /// offset of the directory payload, for error locations.
    ///
    /// Every entry that points into the double or ASCII parameters must lie
    /// inside them.
    pub fn parse(
        directory: &[u8],
        doubles: Option<&[u8]>,
        ascii: Option<&[u8]>,
        at: u64,
    ) -> std::result::Result<Self, ParseError> {
        let r = Reader::at(directory, at);
        let bad = |off: usize, m: String| ParseError::new(Location::Byte(at + off as u64), m);
        let version = r.u16(0)?;
        if version != GEOKEY_DIRECTORY_VERSION {
            return Err(bad(
                0,
                format!("GeoKey directory version {version}, expected {GEOKEY_DIRECTORY_VERSION}"),
            ));
        }
        let count = usize::from(r.u16(6)?);
        let words = directory.len() / 2;
        if GEOKEY_HEADER_WORDS + count * GEOKEY_ENTRY_WORDS > words {
            return Err(bad(
                6,
                format!(
                    "GeoKey directory announces {count} keys but holds room for only {}",
                    words.saturating_sub(GEOKEY_HEADER_WORDS) / GEOKEY_ENTRY_WORDS
                ),
            ));
        }
        let doubles: Vec<f64> = doubles
            .unwrap_or_default()
            .chunks_exact(8)
            .map(|c| {
                let mut b = [0u8; 8];
                b.copy_from_slice(c);
                f64::from_le_bytes(b)
            })
            .collect();
        let ascii = ascii
            .map(|a| String::from_utf8_lossy(a).into_owned())
            .unwrap_or_default();
        let mut keys = Vec::with_capacity(count);
        for k in 0..count {
            let off = 2 * (GEOKEY_HEADER_WORDS + k * GEOKEY_ENTRY_WORDS);
            let key = GeoKey {
                id: r.u16(off)?,
                location: r.u16(off + 2)?,
                count: r.u16(off + 4)?,
                value_offset: r.u16(off + 6)?,
            };
            let end = usize::from(key.value_offset) + usize::from(key.count);
            let fits = match key.location {
                RECORD_GEO_DOUBLE_PARAMS => end <= doubles.len(),
                RECORD_GEO_ASCII_PARAMS => end <= ascii.len(),
                _ => true,
            };
            if !fits {
                return Err(bad(
                    off,
                    format!(
                        "GeoKey {} refers to values {}..{end} of record {}, which holds fewer",
                        key.id, key.value_offset, key.location
                    ),
                ));
            }
            keys.push(key);
        }
        Ok(Self {
            keys,
            doubles,
            ascii,
        })
    }

    /// The entry for key `id`.
    pub fn get(&self, id: u16) -> Option<&GeoKey> {
        self.keys.iter().find(|k| k.id == id)
    }

    /// The inline (location 0) short value of key `id`.
    pub fn short(&self, id: u16) -> Option<u16> {
        self.get(id)
            .filter(|k| k.location == LOCATION_INLINE)
            .map(|k| k.value_offset)
    }

    /// The double values of key `id` (location 34736).
    pub fn double_values(&self, id: u16) -> Option<&[f64]> {
        let k = self
            .get(id)
            .filter(|k| k.location == RECORD_GEO_DOUBLE_PARAMS)?;
        let start = usize::from(k.value_offset);
        self.doubles.get(start..start + usize::from(k.count))
    }

    /// The ASCII value of key `id` (location 34737), without the `|`
    /// terminator.
    pub fn ascii_value(&self, id: u16) -> Option<&str> {
        let k = self
            .get(id)
            .filter(|k| k.location == RECORD_GEO_ASCII_PARAMS)?;
        let start = usize::from(k.value_offset);
        let s = self.ascii.get(start..start + usize::from(k.count))?;
        Some(s.trim_end_matches(['|', '\0']))
    }

    /// The EPSG code of the CRS: ProjectedCSTypeGeoKey (3072) when it holds a
    /// code, else GeographicTypeGeoKey (2048); `None` when undefined (0) or
    /// user-defined (32767).
    pub fn epsg(&self) -> Option<u32> {
        let code = |id| {
            self.short(id)
                .filter(|&v| v != 0 && v != GEOKEY_USER_DEFINED)
                .map(u32::from)
        };
        code(KEY_PROJECTED_CS_TYPE).or_else(|| code(KEY_GEOGRAPHIC_TYPE))
    }
}

/// The GeoKeys of the file, when it has a GeoKey directory record.
pub fn geokeys(vlrs: &[Vlr<'_>]) -> std::result::Result<Option<GeoKeys>, ParseError> {
    let find = |id| vlrs.iter().find(|v| v.is(USER_PROJECTION, id));
    let Some(dir) = find(RECORD_GEOKEY_DIRECTORY) else {
        return Ok(None);
    };
    GeoKeys::parse(
        dir.data,
        find(RECORD_GEO_DOUBLE_PARAMS).map(|v| v.data),
        find(RECORD_GEO_ASCII_PARAMS).map(|v| v.data),
        dir.data_offset,
    )
    .map(Some)
}

/// The CRS stated by the records of a file.
///
/// An OGC WKT record (`LASF_Projection` 2112, else the libLAS copy) gives
/// the WKT and, from its outermost authority, the EPSG code; when the WKT
/// names no code, the GeoKey directory's code (if any) is used. Without WKT
/// the GeoKey directory's EPSG code is the CRS. A user-defined GeoTIFF CRS
/// without WKT is recorded by its citation (`PROJCS["citation"]`, no EPSG
/// code), so that the file's CRS is not silently lost. `None` when the file
/// states nothing.
pub fn crs_from_vlrs(vlrs: &[Vlr<'_>]) -> std::result::Result<Option<Crs>, ParseError> {
    let keys = geokeys(vlrs)?;
    let key_epsg = keys.as_ref().and_then(GeoKeys::epsg);
    let wkt = vlrs
        .iter()
        .find(|v| v.is(USER_PROJECTION, RECORD_OGC_WKT))
        .or_else(|| vlrs.iter().find(|v| v.is(USER_LIBLAS, RECORD_OGC_WKT)))
        .map(|v| String::from_utf8_lossy(v.data).into_owned())
        .filter(|w| !w.trim_matches(['\0', ' ', '\n', '\r', '\t']).is_empty());
    Ok(match (wkt, key_epsg) {
        (Some(wkt), code) => {
            let mut crs = Crs::from_wkt(wkt);
            if crs.epsg.is_none() {
                crs.epsg = code;
            }
            Some(crs)
        }
        (None, Some(code)) => Some(Crs::from_epsg(code)),
        (None, None) => keys.as_ref().and_then(|k| {
            CITATION_KEYS
                .iter()
                .find_map(|&id| k.ascii_value(id))
                .map(str::trim)
                .filter(|c| !c.is_empty())
                .map(|c| Crs {
                    epsg: None,
                    wkt: Some(format!("PROJCS[\"{}\"]", c.replace('"', "'"))),
                })
        }),
    })
}

/// Citation GeoKeys, most specific first: PCSCitationGeoKey (3073),
/// GTCitationGeoKey (1026), GeogCitationGeoKey (2049).
const CITATION_KEYS: [u16; 3] = [3073, 1026, 2049];

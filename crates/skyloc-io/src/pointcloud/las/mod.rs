//! LAS 1.0-1.4 and LAZ point clouds (ASPRS point data record formats 0-10).
//!
//! [`read_bytes`] decodes every point of a file into a [`PointCloud`]:
//!
//! * positions: `X * scale + offset` per axis, in `f64` (the file's CRS and
//!   units: feet stay feet);
//! * intensity: the 16-bit value as `f32`;
//! * classification: formats 0-5 the low 5 bits of the classification byte
//!   (bits 5-7 are the synthetic / key-point / withheld flags), formats
//!   6-10 the full classification byte;
//! * colours (formats 2, 3, 5, 7, 8, 10): the 16-bit red, green, blue values
//!   exactly as stored. Many writers (PDAL / photogrammetry tools among them)
//!   store 8-bit values 0-255 in these 16-bit fields; they are kept as stored,
//!   not rescaled (see [`colors_are_8bit`] to detect that case);
//! * CRS: from the OGC WKT record or the GeoTIFF GeoKeys (see
//!   [`crs_from_vlrs`]).
//!
//! All points are kept: points flagged withheld or overlap are not filtered.
//! GPS time, return numbers, NIR, waveforms and extra bytes are not read
//! into the cloud.
//!
//! LAZ files (point format bit 7 set, LASzip record present) are decompressed
//! with the `laz` crate (the Rust LASzip, also behind Python's `lazrs`); see
//! the LAZ notes below. Uncompressed records are decoded in
//! parallel over fixed blocks of points; both paths give output identical to
//! a serial run.
//!
//! # LAZ
//!
//! The LASzip record and the chunk table are validated before anything is
//! handed to the `laz` crate, and decompressed sizes are bounded by
//! [`MAX_LAZ_EXPANSION`] times the compressed size, so that corrupt files give
//! errors rather than panics or huge allocations. The `laz` crate's decoder
//! itself can panic on corrupt compressed streams; such panics are caught and
//! reported as errors (the default panic hook still prints them to stderr).
//! LAZ is decoded on a small dedicated thread pool (one thread per rayon
//! thread, 64 MiB stacks of reserved, lazily committed memory).

use crate::{ParseError, Result};
use rayon::prelude::*;
use skyloc_core::pointcloud::PointCloud;
use std::path::Path;

mod bytes;
mod header;
mod laz;
mod vlr;

#[cfg(test)]
mod tests;
#[cfg(test)]
pub(crate) mod testutil;

pub use header::{
    EVLR_HEADER_SIZE, GLOBAL_ENCODING_WKT, HEADER_SIZE_1_0, HEADER_SIZE_1_3, HEADER_SIZE_1_4,
    LasHeader, MAX_POINT_FORMAT, POINT_FORMAT_COMPRESSION_BITS, RETURNS_1_4, SIGNATURE,
    VLR_HEADER_SIZE, min_record_length, read_header,
};
pub use laz::MAX_LAZ_EXPANSION;
pub use vlr::{
    GEOKEY_USER_DEFINED, GeoKey, GeoKeys, KEY_GEOGRAPHIC_TYPE, KEY_MODEL_TYPE,
    KEY_PROJECTED_CS_TYPE, RECORD_GEO_ASCII_PARAMS, RECORD_GEO_DOUBLE_PARAMS,
    RECORD_GEOKEY_DIRECTORY, RECORD_LASZIP, RECORD_OGC_WKT, USER_LASZIP, USER_LIBLAS,
    USER_PROJECTION, Vlr, crs_from_vlrs, geokeys, read_vlrs,
};

/// Points decoded per parallel task (uncompressed data) and per batch
/// (sequential LAZ).
const POINTS_PER_TASK: usize = 1 << 16;

/// Byte offset of the classification in formats 0-5 and 6-10.
const CLASS_AT_LEGACY: usize = 15;
const CLASS_AT_1_4: usize = 16;
/// Classification bits of formats 0-5 (bits 5-7 are flags).
const CLASS_MASK_LEGACY: u8 = 0x1F;
/// Byte offset of the intensity.
const INTENSITY_AT: usize = 12;
/// Bytes common to every record format's start that the decoder reads
/// (x, y, z, intensity, return byte(s), classification).
const COMMON_LEN: usize = 20;

/// Where the decoded fields sit in a record.
#[derive(Debug, Clone, Copy)]
struct Layout {
    record_len: usize,
    class_at: usize,
    class_mask: u8,
    rgb_at: Option<usize>,
    scale: [f64; 3],
    offset: [f64; 3],
}

impl Layout {
    fn of(h: &LasHeader) -> Self {
        let legacy = h.point_format < 6;
        let rgb_at = match h.point_format {
            2 => Some(20),
            3 | 5 => Some(28),
            7 | 8 | 10 => Some(30),
            _ => None,
        };
        Self {
            record_len: usize::from(h.point_record_length),
            class_at: if legacy {
                CLASS_AT_LEGACY
            } else {
                CLASS_AT_1_4
            },
            class_mask: if legacy { CLASS_MASK_LEGACY } else { u8::MAX },
            rgb_at,
            scale: h.scale,
            offset: h.offset,
        }
    }
}

/// Mutable output slices for a run of points.
struct Out<'a> {
    positions: &'a mut [[f64; 3]],
    intensity: &'a mut [f32],
    classification: &'a mut [u8],
    colors: Option<&'a mut [[u16; 3]]>,
}

impl<'a> Out<'a> {
    fn len(&self) -> usize {
        self.positions.len()
    }

    /// Split off the first `n` points.
    fn split(self, n: usize) -> Option<(Out<'a>, Out<'a>)> {
        let (p0, p1) = self.positions.split_at_mut_checked(n)?;
        let (i0, i1) = self.intensity.split_at_mut_checked(n)?;
        let (c0, c1) = self.classification.split_at_mut_checked(n)?;
        let (r0, r1) = match self.colors {
            Some(c) => {
                let (a, b) = c.split_at_mut_checked(n)?;
                (Some(a), Some(b))
            }
            None => (None, None),
        };
        Some((
            Out {
                positions: p0,
                intensity: i0,
                classification: c0,
                colors: r0,
            },
            Out {
                positions: p1,
                intensity: i1,
                classification: c1,
                colors: r1,
            },
        ))
    }

    /// Split into consecutive pieces of the given sizes (which must add up
    /// to at most `len()`).
    fn pieces(self, sizes: impl IntoIterator<Item = usize>) -> Vec<Out<'a>> {
        let mut rest = self;
        let mut out = Vec::new();
        for n in sizes {
            match rest.split(n) {
                Some((head, tail)) => {
                    out.push(head);
                    rest = tail;
                }
                None => break,
            }
        }
        out
    }
}

fn le_i32(b: &[u8; COMMON_LEN], at: usize) -> i32 {
    let mut v = [0u8; 4];
    if let Some(s) = b.get(at..at + 4) {
        v.copy_from_slice(s);
    }
    i32::from_le_bytes(v)
}

/// Decode whole records from `records` into `out` (as many as both hold).
fn decode(records: &[u8], layout: &Layout, out: Out<'_>) {
    match layout.rgb_at {
        Some(_) => decode_impl::<true>(records, layout, out),
        None => decode_impl::<false>(records, layout, out),
    }
}

fn decode_impl<const RGB: bool>(records: &[u8], layout: &Layout, out: Out<'_>) {
    let Out {
        positions,
        intensity,
        classification,
        colors,
    } = out;
    let [sx, sy, sz] = layout.scale;
    let [ox, oy, oz] = layout.offset;
    let rgb_at = layout.rgb_at.unwrap_or(0);
    let class_at = layout.class_at;
    let mut colors = colors.map(|c| c.iter_mut());
    for (((rec, pos), inten), class) in records
        .chunks_exact(layout.record_len.max(1))
        .zip(positions.iter_mut())
        .zip(intensity.iter_mut())
        .zip(classification.iter_mut())
    {
        let Some(head) = rec.first_chunk::<COMMON_LEN>() else {
            continue;
        };
        *pos = [
            f64::from(le_i32(head, 0)) * sx + ox,
            f64::from(le_i32(head, 4)) * sy + oy,
            f64::from(le_i32(head, 8)) * sz + oz,
        ];
        *inten = f32::from(u16::from_le_bytes([
            head[INTENSITY_AT],
            head[INTENSITY_AT + 1],
        ]));
        *class = head.get(class_at).copied().unwrap_or(0) & layout.class_mask;
        if RGB
            && let Some(slot) = colors.as_mut().and_then(Iterator::next)
            && let Some(c) = rec.get(rgb_at..).and_then(<[u8]>::first_chunk::<6>)
        {
            *slot = [
                u16::from_le_bytes([c[0], c[1]]),
                u16::from_le_bytes([c[2], c[3]]),
                u16::from_le_bytes([c[4], c[5]]),
            ];
        }
    }
}

/// Allocate the output cloud for `n` points of a format.
fn allocate(n: usize, has_rgb: bool) -> PointCloud {
    PointCloud {
        positions: vec![[0.0; 3]; n],
        colors: has_rgb.then(|| vec![[0u16; 3]; n]),
        intensity: Some(vec![0.0; n]),
        normals: None,
        classification: Some(vec![0; n]),
        crs: None,
    }
}

fn out_of(cloud: &mut PointCloud) -> Out<'_> {
    Out {
        positions: &mut cloud.positions,
        intensity: cloud.intensity.as_deref_mut().unwrap_or_default(),
        classification: cloud.classification.as_deref_mut().unwrap_or_default(),
        colors: cloud.colors.as_deref_mut(),
    }
}

/// Parse a whole LAS or LAZ file held in memory.
///
/// Positions, intensity and classification are always filled; colours when
/// the point format has RGB; the CRS when the file states one. Errors give
/// the byte offset of the problem.
pub fn read_bytes(bytes: &[u8]) -> std::result::Result<PointCloud, ParseError> {
    let header = read_header(bytes)?;
    let vlrs = read_vlrs(bytes, &header)?;
    let crs = crs_from_vlrs(&vlrs)?;
    let n = usize::try_from(header.point_count).map_err(|_| {
        ParseError::new(
            skyloc_core::Location::Byte(107),
            "point count does not fit in memory",
        )
    })?;
    let layout = Layout::of(&header);
    let mut cloud = if header.compressed {
        let plan = laz::prepare(bytes, &header, &vlrs)?;
        let mut cloud = allocate(n, header.has_rgb());
        decode_laz(bytes, &plan, &layout, out_of(&mut cloud))?;
        cloud
    } else {
        let mut cloud = allocate(n, header.has_rgb());
        let start = header.offset_to_point_data as usize;
        // read_header checked that the records fit in the file.
        let records = bytes.get(start..).unwrap_or_default();
        decode_parallel(records, &layout, out_of(&mut cloud));
        cloud
    };
    cloud.crs = crs;
    Ok(cloud)
}

/// Decode uncompressed records in parallel over fixed blocks of points.
fn decode_parallel(records: &[u8], layout: &Layout, out: Out<'_>) {
    let n = out.len();
    let sizes =
        (0..n.div_ceil(POINTS_PER_TASK)).map(|k| POINTS_PER_TASK.min(n - k * POINTS_PER_TASK));
    let pieces = out.pieces(sizes);
    let block_bytes = POINTS_PER_TASK * layout.record_len;
    pieces
        .into_par_iter()
        .zip(records.par_chunks(block_bytes.max(1)))
        .for_each(|(piece, recs)| decode(recs, layout, piece));
}

fn decode_laz(
    bytes: &[u8],
    plan: &laz::Laz,
    layout: &Layout,
    out: Out<'_>,
) -> std::result::Result<(), ParseError> {
    match &plan.plan {
        laz::Plan::Chunks(chunks) => {
            let pieces = out.pieces(chunks.iter().map(|c| c.points));
            let results: Vec<std::result::Result<(), ParseError>> =
                laz::on_decoder_threads(|| {
                    Ok(pieces
                        .into_par_iter()
                        .zip(chunks.par_iter())
                        .map(|(piece, chunk)| {
                            if chunk.points == 0 {
                                return Ok(());
                            }
                            let mut raw = vec![0u8; chunk.points * layout.record_len];
                            laz::decompress_chunk(bytes, plan, chunk, &mut raw)?;
                            decode(&raw, layout, piece);
                            Ok(())
                        })
                        .collect())
                })?;
            // The first error in file order, so the message is deterministic.
            results.into_iter().collect()
        }
        laz::Plan::Sequential { start, end } => laz::on_decoder_threads(|| {
            let mut stream = laz::Sequential::new(bytes, plan, *start, *end)?;
            let n = out.len();
            let sizes = (0..n.div_ceil(POINTS_PER_TASK))
                .map(|k| POINTS_PER_TASK.min(n - k * POINTS_PER_TASK));
            let mut raw = Vec::new();
            for piece in out.pieces(sizes) {
                raw.resize(piece.len() * layout.record_len, 0);
                stream.next(&mut raw)?;
                decode(&raw, layout, piece);
            }
            Ok(())
        }),
    }
}

/// Read a LAS or LAZ file (see [`read_bytes`]); errors name the file.
pub fn read(path: &Path) -> Result<PointCloud> {
    let bytes = skyloc_core::fsutil::read_file(path)?;
    read_bytes(&bytes).map_err(|e| e.in_file(path))
}

/// True when every colour channel is at most 255: the file most likely
/// stores 8-bit colours in the 16-bit LAS fields (multiply by
/// [`skyloc_core::pointcloud::COLOR8_TO_16`] to get true 16-bit values). False
/// for an empty slice.
pub fn colors_are_8bit(colors: &[[u16; 3]]) -> bool {
    !colors.is_empty()
        && colors
            .iter()
            .all(|c| c.iter().all(|&v| v <= u16::from(u8::MAX)))
}

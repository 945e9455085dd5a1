//! LAZ (LASzip-compressed) point data: validation of the LASzip record and
//! of the chunk table, then decompression with the `laz` crate.
//!
//! Everything the `laz` crate would trust is checked here first, so that
//! corrupt input gives an error instead of a panic or a huge allocation:
//! the item list must be the canonical one of the point format (so the
//! decompressed record is the LAS record), the chunk count is bounded by the
//! compressed size before the table is decoded, every chunk must lie inside
//! the compressed data, the chunk point counts must add up to the header's,
//! and for layered (LAS 1.4) chunks the layer sizes each chunk announces
//! must fit in that chunk. The total decompressed size is bounded by
//! [`MAX_LAZ_EXPANSION`] times the compressed size.
//!
//! Chunks are decompressed in parallel (one rayon task per chunk, results
//! written in file order, so the output is the same as a serial run). Data
//! without a chunk table (LAZ 1.0 point-wise compression, or a table the
//! writer could not write) is decompressed sequentially; layered (LAS 1.4)
//! data without a table has its chunks found by walking them.
//!
//! What cannot be validated is the arithmetic-coded content itself, and the
//! `laz` crate is not robust against it: on corrupt streams its decoder can
//! index out of bounds (a panic) and its GPS-time decoders can recurse
//! without bound (a stack overflow, which would abort the process). So the
//! decoding runs on dedicated threads with large stacks, reading through a
//! [`DepthGuard`] that fails the read once the stack grows too deep, inside
//! `catch_unwind` ([`guarded`]); for LAS 1.4 layered data the GPS-time layer
//! (and the other layers the cloud does not use) is not decoded at all.

use super::bytes::Reader;
use super::header::LasHeader;
use super::vlr::{RECORD_LASZIP, USER_LASZIP, Vlr};
use crate::{Location, ParseError};
use laz::laszip::{ChunkTable, ChunkTableEntry};
use laz::{DecompressionSelection, LasZipDecompressor, LazVlr};
use std::io::{Cursor, Read, Seek, SeekFrom};
use std::sync::OnceLock;

/// Largest accepted ratio of decompressed to compressed point bytes. Real
/// LiDAR and photogrammetry compress 5-20x; this bound only stops a small
/// corrupt file from claiming billions of points.
pub const MAX_LAZ_EXPANSION: u64 = 2048;

/// LASzip compressor: one stream, no chunks (LAZ 1.0).
const COMPRESSOR_POINTWISE: u16 = 1;
/// LASzip compressor: point-wise in chunks (point formats 0-5).
const COMPRESSOR_POINTWISE_CHUNKED: u16 = 2;
/// LASzip compressor: layered chunks (point formats 6-10).
const COMPRESSOR_LAYERED_CHUNKED: u16 = 3;
/// Chunk size values that mean "variable-size chunks".
const VARIABLE_CHUNK_SIZES: [u32; 2] = [0, u32::MAX];
/// Chunk size given to the `laz` crate for unchunked (point-wise) data.
const POINTWISE_CHUNK_SIZE: u32 = u32::MAX - 1;
/// Bytes of the chunk-table offset at the start of chunked LAZ data.
const CHUNK_TABLE_OFFSET_SIZE: u64 = 8;
/// Bytes of the chunk table's version and chunk count.
const CHUNK_TABLE_HEADER_SIZE: u64 = 8;
/// Bytes of a layered chunk's point count.
const LAYERED_COUNT_SIZE: usize = 4;
/// Bytes of one layer size in a layered chunk.
const LAYER_SIZE_SIZE: usize = 4;

// Offsets inside the LASzip VLR payload.
const AT_COMPRESSOR: usize = 0;
const AT_CHUNK_SIZE: usize = 12;
const AT_ITEM_COUNT: usize = 32;
const AT_ITEMS: usize = 34;
const ITEM_SIZE: usize = 6;

// LASzip item type IDs.
const ITEM_BYTE: u16 = 0;
const ITEM_POINT10: u16 = 6;
const ITEM_GPSTIME: u16 = 7;
const ITEM_RGB12: u16 = 8;
const ITEM_WAVEPACKET13: u16 = 9;
const ITEM_POINT14: u16 = 10;
const ITEM_RGB14: u16 = 11;
const ITEM_RGBNIR14: u16 = 12;
const ITEM_WAVEPACKET14: u16 = 13;
const ITEM_BYTE14: u16 = 14;

/// Uncompressed size of each fixed-size LASzip item.
fn item_size(item: u16) -> Option<u16> {
    Some(match item {
        ITEM_POINT10 => 20,
        ITEM_GPSTIME => 8,
        ITEM_RGB12 | ITEM_RGB14 => 6,
        ITEM_WAVEPACKET13 | ITEM_WAVEPACKET14 => 29,
        ITEM_POINT14 => 30,
        ITEM_RGBNIR14 => 8,
        _ => return None,
    })
}

/// Number of layers each layered item has in a LAS 1.4 chunk.
fn item_layers(item: u16, size: u16) -> usize {
    match item {
        ITEM_POINT14 => 9,
        ITEM_RGBNIR14 => 2,
        ITEM_BYTE14 => usize::from(size),
        _ => 1,
    }
}

/// The canonical LASzip items of point format `format` (without the
/// trailing extra-bytes item).
fn canonical_items(format: u8) -> &'static [u16] {
    match format {
        0 => &[ITEM_POINT10],
        1 => &[ITEM_POINT10, ITEM_GPSTIME],
        2 => &[ITEM_POINT10, ITEM_RGB12],
        3 => &[ITEM_POINT10, ITEM_GPSTIME, ITEM_RGB12],
        4 => &[ITEM_POINT10, ITEM_GPSTIME, ITEM_WAVEPACKET13],
        5 => &[ITEM_POINT10, ITEM_GPSTIME, ITEM_RGB12, ITEM_WAVEPACKET13],
        6 => &[ITEM_POINT14],
        7 => &[ITEM_POINT14, ITEM_RGB14],
        8 => &[ITEM_POINT14, ITEM_RGBNIR14],
        9 => &[ITEM_POINT14, ITEM_WAVEPACKET14],
        _ => &[ITEM_POINT14, ITEM_RGBNIR14, ITEM_WAVEPACKET14],
    }
}

/// One chunk of compressed points.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Chunk {
    /// File offset of the chunk's first byte.
    pub start: usize,
    /// Compressed bytes.
    pub len: usize,
    /// Points in the chunk.
    pub points: usize,
}

/// How the compressed data is to be decompressed.
#[derive(Debug)]
pub(crate) enum Plan {
    /// Independent chunks (decompressed in parallel).
    Chunks(Vec<Chunk>),
    /// One sequential stream from `start` to `end` (file offsets).
    Sequential { start: usize, end: usize },
}

/// A validated LAZ description: the `laz` crate's VLR plus the plan.
#[derive(Debug)]
pub(crate) struct Laz {
    /// The file's LASzip description (for sequential decompression).
    pub vlr: LazVlr,
    /// The same with a fixed, huge chunk size: one decompressor per chunk
    /// never resets inside it.
    pub chunk_vlr: LazVlr,
    pub plan: Plan,
}

fn err(at: u64, message: impl Into<String>) -> ParseError {
    ParseError::new(Location::Byte(at), message)
}

fn laz_err(at: u64, e: impl std::fmt::Display) -> ParseError {
    err(at, format!("LAZ decompression failed: {e}"))
}

/// Run a call into the `laz` crate, turning a panic into an error.
///
/// The arithmetic decoder of the `laz` crate indexes its model tables with
/// values taken from the bit stream; corrupt streams (which no validation
/// short of decoding can detect) make it index out of bounds and panic, as
/// do its debug assertions. This is the last line of defence: the panic is
/// caught here quietly ([`skyloc_core::guard::catch_quiet`]: nothing reaches
/// stderr) and reported as
/// a parse error at `at`. Everything that can be validated beforehand is.
fn guarded<T>(at: u64, f: impl FnOnce() -> Result<T, ParseError>) -> Result<T, ParseError> {
    skyloc_core::guard::catch_quiet(f)
        .unwrap_or_else(|_| Err(err(at, "corrupt LAZ data: the LASzip decoder failed on it")))
}

/// Validate the LASzip record and the compressed data layout of a file.
pub(crate) fn prepare(
    bytes: &[u8],
    header: &LasHeader,
    vlrs: &[Vlr<'_>],
) -> Result<Laz, ParseError> {
    let Some(record) = vlrs.iter().find(|v| v.is(USER_LASZIP, RECORD_LASZIP)) else {
        return Err(err(
            104,
            "point format marks the data as LAZ-compressed but the file has no LASzip record \
             (`laszip encoded` 22204)",
        ));
    };
    let at = record.data_offset;
    let r = Reader::at(record.data, at);
    let compressor = r.u16(AT_COMPRESSOR)?;
    let chunk_size = r.u32(AT_CHUNK_SIZE)?;
    let item_count = usize::from(r.u16(AT_ITEM_COUNT)?);
    let record_len = usize::from(header.point_record_length);

    // Items: the canonical list of the point format, plus extra bytes.
    let canonical = canonical_items(header.point_format);
    let layered = header.point_format >= 6;
    let mut expected: Vec<(u16, u16)> = canonical
        .iter()
        .map(|&t| (t, item_size(t).unwrap_or(0)))
        .collect();
    let base: usize = expected.iter().map(|&(_, s)| usize::from(s)).sum();
    if record_len > base {
        let extra = u16::try_from(record_len - base).unwrap_or(u16::MAX);
        expected.push((if layered { ITEM_BYTE14 } else { ITEM_BYTE }, extra));
    }
    if item_count != expected.len() {
        return Err(err(
            at + AT_ITEM_COUNT as u64,
            format!(
                "LASzip record lists {item_count} items; point format {} with {record_len}-byte \
                 records needs {}",
                header.point_format,
                expected.len()
            ),
        ));
    }
    let mut layers = 0usize;
    for (k, &(kind, size)) in expected.iter().enumerate() {
        let off = AT_ITEMS + k * ITEM_SIZE;
        let got_kind = r.u16(off)?;
        let got_size = r.u16(off + 2)?;
        let version = r.u16(off + 4)?;
        if got_kind != kind || got_size != size {
            return Err(err(
                at + off as u64,
                format!(
                    "LASzip item {k} is type {got_kind} of {got_size} bytes; point format {} needs \
                     type {kind} of {size} bytes",
                    header.point_format
                ),
            ));
        }
        let versions: &[u16] = if layered { &[3, 4] } else { &[1, 2] };
        if !versions.contains(&version) {
            return Err(err(
                at + off as u64 + 4,
                format!("unsupported LASzip item version {version} for item type {kind}"),
            ));
        }
        layers += item_layers(kind, size);
    }
    let compressor_ok = if layered {
        compressor == COMPRESSOR_LAYERED_CHUNKED
    } else {
        compressor == COMPRESSOR_POINTWISE || compressor == COMPRESSOR_POINTWISE_CHUNKED
    };
    if !compressor_ok {
        return Err(err(
            at + AT_COMPRESSOR as u64,
            format!(
                "LASzip compressor type {compressor} does not fit point format {}",
                header.point_format
            ),
        ));
    }
    let mut vlr_data = record.data.to_vec();
    if compressor == COMPRESSOR_POINTWISE {
        // One stream, no chunks: the chunk size is meaningless, but the `laz`
        // crate panics on a "variable" one without a chunk table.
        if let Some(cs) = vlr_data.get_mut(AT_CHUNK_SIZE..AT_CHUNK_SIZE + 4) {
            cs.copy_from_slice(&POINTWISE_CHUNK_SIZE.to_le_bytes());
        }
    }
    let vlr =
        LazVlr::from_buffer(&vlr_data).map_err(|e| err(at, format!("bad LASzip record: {e}")))?;
    if let Some(cs) = vlr_data.get_mut(AT_CHUNK_SIZE..AT_CHUNK_SIZE + 4) {
        cs.copy_from_slice(&POINTWISE_CHUNK_SIZE.to_le_bytes());
    }
    let chunk_vlr =
        LazVlr::from_buffer(&vlr_data).map_err(|e| err(at, format!("bad LASzip record: {e}")))?;

    let data_start = u64::from(header.offset_to_point_data);
    let file_len = bytes.len() as u64;
    let data_end = if header.evlr_count > 0 && header.evlr_start >= data_start {
        header.evlr_start.min(file_len)
    } else {
        file_len
    };
    let compressed_len = data_end.saturating_sub(data_start);
    let raw_len = header
        .point_data_len()
        .filter(|&n| n <= compressed_len.saturating_mul(MAX_LAZ_EXPANSION));
    if raw_len.is_none() {
        return Err(err(
            107,
            format!(
                "{} points of {record_len} bytes cannot come from {compressed_len} bytes of LAZ data \
                 (more than {MAX_LAZ_EXPANSION}x expansion)",
                header.point_count
            ),
        ));
    }
    let to_usize = |v: u64| usize::try_from(v).map_err(|_| err(data_start, "LAZ data too large"));
    if header.point_count == 0 {
        return Ok(Laz {
            vlr: vlr.clone(),
            chunk_vlr: chunk_vlr.clone(),
            plan: Plan::Chunks(Vec::new()),
        });
    }
    if compressor == COMPRESSOR_POINTWISE {
        return Ok(Laz {
            vlr: vlr.clone(),
            chunk_vlr: chunk_vlr.clone(),
            plan: Plan::Sequential {
                start: to_usize(data_start)?,
                end: to_usize(data_end)?,
            },
        });
    }

    let variable = VARIABLE_CHUNK_SIZES.contains(&chunk_size);
    let geometry = Geometry {
        data_start,
        record_len: record_len as u64,
        point_count: header.point_count,
        chunk_size: (!variable).then_some(u64::from(chunk_size)),
        layers: layered.then_some(layers),
    };
    let table = read_chunk_table(bytes, &geometry)?;
    let chunks = match table {
        Some(chunks) => chunks,
        None if layered => walk_layered_chunks(bytes, &geometry, data_end)?,
        None if variable => {
            return Err(err(
                data_start,
                "LAZ data with variable-size chunks has no chunk table",
            ));
        }
        None => {
            return Ok(Laz {
                vlr: vlr.clone(),
                chunk_vlr: chunk_vlr.clone(),
                plan: Plan::Sequential {
                    start: to_usize(data_start)?,
                    end: to_usize(data_end)?,
                },
            });
        }
    };
    Ok(Laz {
        vlr,
        chunk_vlr,
        plan: Plan::Chunks(chunks),
    })
}

/// What is known about the chunked data before reading the table.
#[derive(Debug)]
struct Geometry {
    data_start: u64,
    record_len: u64,
    point_count: u64,
    /// Points per chunk, `None` for variable-size chunks.
    chunk_size: Option<u64>,
    /// Layer count of a layered chunk, `None` for point-wise chunks.
    layers: Option<usize>,
}

impl Geometry {
    /// Bytes a layered chunk's header (raw first point, count, layer sizes)
    /// takes.
    fn layered_header_len(&self, layers: usize) -> u64 {
        self.record_len + (LAYERED_COUNT_SIZE + LAYER_SIZE_SIZE * layers) as u64
    }
}

/// Read and validate the chunk table. `Ok(None)` when the data has none.
fn read_chunk_table(bytes: &[u8], g: &Geometry) -> Result<Option<Vec<Chunk>>, ParseError> {
    let file_len = bytes.len() as u64;
    let r = Reader::new(bytes);
    let first = g.data_start + CHUNK_TABLE_OFFSET_SIZE;
    if first > file_len {
        return Err(err(
            g.data_start,
            "LAZ data too short for its chunk-table offset",
        ));
    }
    let at = usize::try_from(g.data_start).map_err(|_| err(g.data_start, "offset too large"))?;
    let stated = r.i64(at)?;
    if stated > g.data_start as i64 {
        // The offset the writer stored: it must be right.
        return parse_table(bytes, g, stated as u64).map(Some);
    }
    // A writer that could not seek back puts the offset in the last 8 bytes
    // (LASzip convention); those may equally be point data, so any failure
    // here means "no table".
    let tail = file_len
        .checked_sub(CHUNK_TABLE_OFFSET_SIZE)
        .filter(|&t| t >= first)
        .and_then(|t| usize::try_from(t).ok())
        .and_then(|t| r.i64(t).ok());
    match tail {
        Some(off) if off > g.data_start as i64 => Ok(parse_table(bytes, g, off as u64).ok()),
        _ => Ok(None),
    }
}

fn parse_table(bytes: &[u8], g: &Geometry, table_at: u64) -> Result<Vec<Chunk>, ParseError> {
    let file_len = bytes.len() as u64;
    let first = g.data_start + CHUNK_TABLE_OFFSET_SIZE;
    if table_at < first || table_at.saturating_add(CHUNK_TABLE_HEADER_SIZE) > file_len {
        return Err(err(
            g.data_start,
            format!(
                "LAZ chunk table offset {table_at} is outside the data (bytes {first}..{file_len})"
            ),
        ));
    }
    let region = table_at - first;
    let table_pos = usize::try_from(table_at).map_err(|_| err(table_at, "offset too large"))?;
    let count = u64::from(Reader::new(bytes).u32(table_pos + 4)?);
    // Each non-empty chunk starts with one raw point record; writers may
    // add one empty chunk at the end (laz-rs does when finishing).
    let max_chunks = (region / g.record_len.max(1) + 1).min(g.point_count) + 1;
    let needed = g.chunk_size.map(|cs| g.point_count.div_ceil(cs));
    let fits_needed = needed.is_none_or(|n| count == n || count == n + 1);
    if count > max_chunks || !fits_needed {
        return Err(err(
            table_at + 4,
            match needed {
                Some(n) if !fits_needed => format!(
                    "LAZ chunk table has {count} chunks; {} points in chunks of {} need {n}",
                    g.point_count,
                    g.chunk_size.unwrap_or(0)
                ),
                _ => format!(
                    "LAZ chunk table has {count} chunks, impossible for {} points in {region} bytes",
                    g.point_count
                ),
            },
        ));
    }
    let table_bytes = bytes.get(table_pos..).unwrap_or_default();
    let mut cursor = Cursor::new(table_bytes);
    let table = guarded(table_at, || {
        ChunkTable::read(&mut cursor, g.chunk_size.is_none())
            .map_err(|e| err(table_at, format!("unreadable LAZ chunk table: {e}")))
    })?;
    let entries: &[ChunkTableEntry] = table.as_ref();
    if entries.len() as u64 != count {
        return Err(err(
            table_at,
            "LAZ chunk table decoded to the wrong number of chunks",
        ));
    }

    let mut chunks = Vec::with_capacity(entries.len());
    let mut pos = first;
    let mut points_left = g.point_count;
    for (k, e) in entries.iter().enumerate() {
        let points = match g.chunk_size {
            Some(cs) => cs.min(points_left),
            None => e.point_count,
        };
        let bad = |m: String| err(table_at, format!("LAZ chunk {k}: {m}"));
        if points > points_left {
            return Err(bad(format!(
                "{points} points, more than the {points_left} the header leaves"
            )));
        }
        let end = pos
            .checked_add(e.byte_count)
            .filter(|&end| end <= table_at)
            .ok_or_else(|| {
                bad(format!(
                    "{} bytes from byte {pos} run past the chunk table at {table_at}",
                    e.byte_count
                ))
            })?;
        if points > 0 && e.byte_count < g.record_len {
            return Err(bad(format!(
                "{} bytes cannot hold {points} points",
                e.byte_count
            )));
        }
        let chunk = Chunk {
            start: usize::try_from(pos).map_err(|_| bad("offset too large".into()))?,
            len: usize::try_from(e.byte_count).map_err(|_| bad("too large".into()))?,
            points: usize::try_from(points).map_err(|_| bad("too many points".into()))?,
        };
        if let Some(layers) = g.layers
            && points > 0
        {
            check_layered_chunk(bytes, g, layers, &chunk)?;
        }
        chunks.push(chunk);
        pos = end;
        points_left -= points;
    }
    if points_left != 0 {
        return Err(err(
            table_at,
            format!(
                "LAZ chunk table holds {} points, the header says {}",
                g.point_count - points_left,
                g.point_count
            ),
        ));
    }
    Ok(chunks)
}

/// Sum of the layer sizes a layered chunk announces; checks that its header
/// and layers fit in `avail` bytes. Returns (points in chunk, total bytes).
fn layered_chunk_extent(
    bytes: &[u8],
    g: &Geometry,
    layers: usize,
    start: usize,
    avail: u64,
) -> Result<(u64, u64), ParseError> {
    let head = g.layered_header_len(layers);
    let at = start as u64;
    if head > avail {
        return Err(err(
            at,
            format!("layered LAZ chunk header needs {head} bytes, {avail} left"),
        ));
    }
    let r = Reader::at(bytes.get(start..).unwrap_or_default(), at);
    let count_at = usize::try_from(g.record_len).map_err(|_| err(at, "record too large"))?;
    let points = u64::from(r.u32(count_at)?);
    let mut total = head;
    for k in 0..layers {
        let size = u64::from(r.u32(count_at + LAYERED_COUNT_SIZE + LAYER_SIZE_SIZE * k)?);
        total += size;
    }
    if total > avail {
        return Err(err(
            at,
            format!(
                "layered LAZ chunk announces {total} bytes of layers, only {avail} bytes are there"
            ),
        ));
    }
    Ok((points, total))
}

fn check_layered_chunk(
    bytes: &[u8],
    g: &Geometry,
    layers: usize,
    chunk: &Chunk,
) -> Result<(), ParseError> {
    layered_chunk_extent(bytes, g, layers, chunk.start, chunk.len as u64).map(|_| ())
}

/// Build the chunk list of layered data without a chunk table by walking
/// the chunks: each states its point count and layer sizes.
fn walk_layered_chunks(
    bytes: &[u8],
    g: &Geometry,
    data_end: u64,
) -> Result<Vec<Chunk>, ParseError> {
    let layers = g.layers.unwrap_or(0);
    let mut pos = g.data_start + CHUNK_TABLE_OFFSET_SIZE;
    let mut points_left = g.point_count;
    let mut chunks = Vec::new();
    while points_left > 0 {
        let start = usize::try_from(pos).map_err(|_| err(pos, "offset too large"))?;
        let (points, len) =
            layered_chunk_extent(bytes, g, layers, start, data_end.saturating_sub(pos))?;
        if points == 0 || points > points_left {
            return Err(err(
                pos,
                format!("layered LAZ chunk of {points} points; {points_left} points remain"),
            ));
        }
        chunks.push(Chunk {
            start,
            len: usize::try_from(len).map_err(|_| err(pos, "chunk too large"))?,
            points: usize::try_from(points).map_err(|_| err(pos, "chunk too large"))?,
        });
        pos += len;
        points_left -= points;
    }
    Ok(chunks)
}

/// Stack of each LAZ decoder thread (reserved address space; pages are
/// only committed when used).
const LAZ_THREAD_STACK: usize = 64 << 20;
/// Deepest stack the decoder may reach before its input is cut off.
///
/// The `laz` crate's GPS-time decoders (like LASzip's) call themselves
/// each time the stream says "switch sequence"; a corrupt stream can say
/// so without end while consuming almost no input, which would overflow
/// the stack (an abort, not a catchable panic). The decoder's reader
/// checks the stack depth at every byte it hands out and fails past this
/// depth; between two bytes the recursion can grow by at most a few MiB,
/// well inside [`LAZ_THREAD_STACK`].
const LAZ_MAX_STACK_DEPTH: usize = 8 << 20;
/// Bytes standing in for the chunk-table offset in front of a lone chunk
/// (the sequential decompressor skips them when it cannot seek).
const NO_TABLE_OFFSET: [u8; 8] = [0; 8];

/// The dedicated decoder threads (large stacks, see [`LAZ_MAX_STACK_DEPTH`]).
fn pool() -> Result<&'static rayon::ThreadPool, ParseError> {
    static POOL: OnceLock<Option<rayon::ThreadPool>> = OnceLock::new();
    POOL.get_or_init(|| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(rayon::current_num_threads())
            .stack_size(LAZ_THREAD_STACK)
            .thread_name(|i| format!("skyloc-laz-{i}"))
            .build()
            .ok()
    })
    .as_ref()
    .ok_or_else(|| err(0, "cannot start the LAZ decoder threads"))
}

/// Run `f` on the LAZ decoder threads.
pub(crate) fn on_decoder_threads<T: Send>(
    f: impl FnOnce() -> Result<T, ParseError> + Send,
) -> Result<T, ParseError> {
    pool()?.install(f)
}

/// Address of a local of the calling frame: a measure of stack depth.
#[inline(never)]
fn stack_position() -> usize {
    let marker = 0u8;
    std::hint::black_box(&marker) as *const u8 as usize
}

/// The decoder's input: reads from `inner`, refuses to seek (so the
/// `laz` crate reads strictly in order), and fails once the stack below
/// the point where it was made is deeper than [`LAZ_MAX_STACK_DEPTH`].
pub(crate) struct DepthGuard<R> {
    inner: R,
    base: usize,
}

impl<R: Read> DepthGuard<R> {
    pub(crate) fn new(inner: R) -> Self {
        Self {
            inner,
            base: stack_position(),
        }
    }
}

impl<R: Read> Read for DepthGuard<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if stack_position().abs_diff(self.base) > LAZ_MAX_STACK_DEPTH {
            return Err(std::io::Error::other(
                "LAZ decoder recursion too deep (corrupt GPS time stream)",
            ));
        }
        self.inner.read(buf)
    }
}

impl<R> Seek for DepthGuard<R> {
    fn seek(&mut self, _pos: SeekFrom) -> std::io::Result<u64> {
        Err(std::io::Error::new(
            std::io::ErrorKind::Unsupported,
            "sequential LAZ stream",
        ))
    }
}

/// The fields the cloud needs; for layered (LAS 1.4) data the other layers
/// (GPS time among them) are not decoded at all.
fn selection() -> DecompressionSelection {
    DecompressionSelection(
        DecompressionSelection::XY_RETURNS_CHANNEL
            | DecompressionSelection::Z
            | DecompressionSelection::CLASSIFICATION
            | DecompressionSelection::INTENSITY
            | DecompressionSelection::RGB,
    )
}

/// Decompress one chunk into `out` (exactly `chunk.points` records). Call
/// on the decoder threads.
pub(crate) fn decompress_chunk(
    bytes: &[u8],
    laz: &Laz,
    chunk: &Chunk,
    out: &mut [u8],
) -> Result<(), ParseError> {
    let at = chunk.start as u64;
    let data = chunk
        .start
        .checked_add(chunk.len)
        .and_then(|end| bytes.get(chunk.start..end))
        .ok_or_else(|| err(at, "LAZ chunk outside the file"))?;
    guarded(at, || {
        let src = DepthGuard::new(NO_TABLE_OFFSET.as_slice().chain(data));
        let mut d = LasZipDecompressor::selective(src, laz.chunk_vlr.clone(), selection())
            .map_err(|e| laz_err(at, e))?;
        d.decompress_many(out).map_err(|e| laz_err(at, e))
    })
}

/// A sequential decompressor over `bytes[start..end]`; `next` fills whole
/// records. Make and use it on the decoder threads.
pub(crate) struct Sequential<'a> {
    inner: LasZipDecompressor<'a, DepthGuard<&'a [u8]>>,
    at: u64,
}

impl<'a> Sequential<'a> {
    pub(crate) fn new(
        bytes: &'a [u8],
        laz: &Laz,
        start: usize,
        end: usize,
    ) -> Result<Self, ParseError> {
        let at = start as u64;
        let data = bytes
            .get(start..end)
            .ok_or_else(|| err(at, "LAZ data outside the file"))?;
        let inner = guarded(at, || {
            LasZipDecompressor::selective(DepthGuard::new(data), laz.vlr.clone(), selection())
                .map_err(|e| laz_err(at, e))
        })?;
        Ok(Self { inner, at })
    }

    pub(crate) fn next(&mut self, out: &mut [u8]) -> Result<(), ParseError> {
        let at = self.at;
        let inner = &mut self.inner;
        guarded(at, || {
            inner.decompress_many(out).map_err(|e| laz_err(at, e))
        })
    }
}

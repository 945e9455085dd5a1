//! Retrieval inputs: `.npy` matrices (f32/f16), name lists, GTA-UAV pair
//! JSON, gallery locations (GTA tile names or CSV), ranked-list text files.

use std::collections::HashMap;
use std::path::Path;

use serde::Deserialize;

use crate::error::{read_bytes, read_text};
use crate::{Error, Result};

const NPY_MAGIC: &[u8] = b"\x93NUMPY";
/// Largest accepted `.npy` header (numpy itself writes at most a few hundred bytes).
const NPY_MAX_HEADER: usize = 1 << 20;
const F32_BYTES: usize = 4;
const F16_BYTES: usize = 2;

/// A row-major 2-D f32 matrix read from `.npy`.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyMatrix {
    /// Rows.
    pub rows: usize,
    /// Columns (1 for a 1-D array).
    pub cols: usize,
    /// Row-major values (f16 input converted exactly to f32).
    pub data: Vec<f32>,
}

/// Exact f16 (IEEE binary16) to f32 conversion.
pub fn f16_to_f32(h: u16) -> f32 {
    let sign = u32::from(h >> 15) << 31;
    let exp = u32::from((h >> 10) & 0x1f);
    let man = u32::from(h & 0x3ff);
    let bits = match (exp, man) {
        (0, 0) => sign,
        (0, m) => {
            // subnormal: value = m * 2^-24
            let v = m as f32 * f32::from_bits(0x3380_0000); // 2^-24
            return if sign != 0 { -v } else { v };
        }
        (0x1f, 0) => sign | 0x7f80_0000,
        (0x1f, m) => sign | 0x7fc0_0000 | (m << 13),
        (e, m) => sign | ((e + 127 - 15) << 23) | (m << 13),
    };
    f32::from_bits(bits)
}

/// f32 to f16 (IEEE binary16), rounded to nearest, ties to even; values
/// beyond the f16 range become infinities, NaN stays NaN.
pub fn f32_to_f16(x: f32) -> u16 {
    const F16_EXP_BIAS: i32 = 15;
    const F32_EXP_BIAS: i32 = 127;
    const MANTISSA_SHIFT: u32 = 13;
    let bits = x.to_bits();
    let sign = ((bits >> 16) & 0x8000) as u16;
    let exp = ((bits >> 23) & 0xff) as i32;
    let man = bits & 0x007f_ffff;
    if exp == 0xff {
        return sign | 0x7c00 | if man != 0 { 0x0200 } else { 0 };
    }
    let e = exp - F32_EXP_BIAS + F16_EXP_BIAS;
    if e >= 0x1f {
        return sign | 0x7c00;
    }
    // Round `m` (with `shift` bits to drop) to nearest, ties to even.
    let round = |m: u32, shift: u32| -> u32 {
        let half = 1u32 << (shift - 1);
        let rest = m & ((1u32 << shift) - 1);
        let q = m >> shift;
        if rest > half || (rest == half && q & 1 == 1) {
            q + 1
        } else {
            q
        }
    };
    if e <= 0 {
        // Subnormal (or zero) in f16: value = q * 2^-24.
        if e < -10 {
            return sign;
        }
        let m = man | 0x0080_0000;
        let shift = (MANTISSA_SHIFT as i32 + 1 - e) as u32;
        return sign | round(m, shift) as u16;
    }
    // Normal; a mantissa carry moves into the exponent (and may reach inf).
    let q = round(man, MANTISSA_SHIFT);
    sign | (((e as u32) << 10) + q) as u16
}

/// Encodes a row-major matrix as `.npy` f16 bytes (version 1.0, `<f2`),
/// each value rounded by [`f32_to_f16`].
pub fn encode_npy_f16(rows: usize, cols: usize, data: &[f32]) -> Vec<u8> {
    let mut out = npy_header("<f2", rows, cols);
    out.reserve(data.len() * F16_BYTES);
    for v in data {
        out.extend_from_slice(&f32_to_f16(*v).to_le_bytes());
    }
    out
}

fn npy_header(descr: &str, rows: usize, cols: usize) -> Vec<u8> {
    const ALIGN: usize = 64;
    let mut header =
        format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': ({rows}, {cols}), }}");
    let total = NPY_MAGIC.len() + 4 + header.len() + 1;
    header.push_str(&" ".repeat((ALIGN - total % ALIGN) % ALIGN));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len());
    out.extend_from_slice(NPY_MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out
}

/// Parses a little-endian `.npy` of dtype `<f4` or `<f2`, C order, 1-D or
/// 2-D. Errors name the byte offset; NaN/inf values are rejected (row, col).
pub fn parse_npy(bytes: &[u8]) -> std::result::Result<NpyMatrix, String> {
    if bytes.get(..NPY_MAGIC.len()) != Some(NPY_MAGIC) {
        return Err("byte 0: not an .npy file (bad magic)".into());
    }
    let major = *bytes.get(6).ok_or("byte 6: truncated header")?;
    let (hlen, hstart) = match major {
        1 => {
            let b = bytes.get(8..10).ok_or("byte 8: truncated header")?;
            (usize::from(u16::from_le_bytes([b[0], b[1]])), 10)
        }
        2 | 3 => {
            let b = bytes.get(8..12).ok_or("byte 8: truncated header")?;
            (u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize, 12)
        }
        v => return Err(format!("byte 6: unsupported .npy version {v}")),
    };
    if hlen > NPY_MAX_HEADER {
        return Err(format!("byte 8: header length {hlen} too large"));
    }
    let header = bytes
        .get(hstart..hstart + hlen)
        .ok_or_else(|| format!("byte {hstart}: header of {hlen} bytes truncated"))?;
    let header =
        std::str::from_utf8(header).map_err(|_| format!("byte {hstart}: header not text"))?;
    let descr = dict_value(header, "descr").ok_or("header: no 'descr'")?;
    let elem = match descr.trim_matches(|c| c == '\'' || c == '"') {
        "<f4" => F32_BYTES,
        "<f2" => F16_BYTES,
        d => return Err(format!("header: dtype {d} not supported (need <f4 or <f2)")),
    };
    let fortran = dict_value(header, "fortran_order").ok_or("header: no 'fortran_order'")?;
    if fortran.trim() != "False" {
        return Err("header: fortran_order arrays are not supported".into());
    }
    let shape = header
        .find("'shape'")
        .and_then(|i| header.get(i..))
        .and_then(|s| Some((s.find('(')?, s.find(')')?, s)))
        .and_then(|(a, b, s)| s.get(a + 1..b))
        .ok_or("header: no 'shape' tuple")?;
    let dims: Vec<usize> = shape
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<usize>()
                .map_err(|_| format!("header: bad shape entry '{s}'"))
        })
        .collect::<std::result::Result<_, _>>()?;
    let (rows, cols) = match dims.as_slice() {
        [n] => (*n, 1),
        [n, d] => (*n, *d),
        _ => return Err(format!("header: shape ({shape}) is not 1-D or 2-D")),
    };
    let data_start = hstart + hlen;
    let count = rows.checked_mul(cols).ok_or("header: shape overflows")?;
    let nbytes = count.checked_mul(elem).ok_or("header: shape overflows")?;
    let body = bytes.get(data_start..).unwrap_or(&[]);
    if body.len() != nbytes {
        return Err(format!(
            "byte {data_start}: {} data bytes for shape ({rows}, {cols}) of {elem}-byte values (need {nbytes})",
            body.len()
        ));
    }
    let data: Vec<f32> = if elem == F32_BYTES {
        body.chunks_exact(F32_BYTES)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    } else {
        body.chunks_exact(F16_BYTES)
            .map(|c| f16_to_f32(u16::from_le_bytes([c[0], c[1]])))
            .collect()
    };
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        return Err(format!(
            "byte {}: value at row {}, column {} is not finite",
            data_start + i * elem,
            i / cols.max(1),
            i % cols.max(1)
        ));
    }
    Ok(NpyMatrix { rows, cols, data })
}

fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let k = header
        .find(&format!("'{key}'"))
        .or_else(|| header.find(&format!("\"{key}\"")))?;
    let rest = header.get(k + key.len() + 2..)?;
    let rest = rest.trim_start().strip_prefix(':')?.trim_start();
    let end = rest.find([',', '}']).unwrap_or(rest.len());
    rest.get(..end).map(str::trim)
}

/// Reads a `.npy` matrix (see [`parse_npy`]); errors name the file.
pub fn read_npy(path: &Path) -> Result<NpyMatrix> {
    let bytes = read_bytes(path)?;
    parse_npy(&bytes).map_err(|m| Error::file(path, m))
}

/// Writes a row-major f32 matrix as `.npy` (version 1.0, `<f4`).
pub fn write_npy_f32(path: &Path, rows: usize, cols: usize, data: &[f32]) -> Result<()> {
    if rows.checked_mul(cols) != Some(data.len()) {
        return Err(Error::invalid("write_npy_f32: size mismatch"));
    }
    let bytes = encode_npy_f32(rows, cols, data);
    std::fs::write(path, bytes).map_err(|source| Error::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Encodes a row-major f32 matrix as `.npy` bytes (version 1.0, `<f4`).
pub fn encode_npy_f32(rows: usize, cols: usize, data: &[f32]) -> Vec<u8> {
    let mut out = npy_header("<f4", rows, cols);
    out.reserve(data.len() * F32_BYTES);
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// Reads a name list (one name per line, surrounding whitespace trimmed,
/// trailing empty lines ignored). Errors on empty or duplicate names,
/// naming the line.
pub fn read_names(path: &Path) -> Result<Vec<String>> {
    let text = read_text(path)?;
    let lines: Vec<&str> = text.lines().collect();
    let end = lines
        .iter()
        .rposition(|l| !l.trim().is_empty())
        .map_or(0, |i| i + 1);
    let mut seen = HashMap::new();
    let mut out = Vec::with_capacity(end);
    for (i, l) in lines.iter().take(end).enumerate() {
        let name = l.trim();
        if name.is_empty() {
            return Err(Error::line(path, i + 1, "empty name"));
        }
        if let Some(first) = seen.insert(name.to_string(), i + 1) {
            return Err(Error::line(
                path,
                i + 1,
                format!("duplicate name '{name}' (first on line {first})"),
            ));
        }
        out.push(name.to_string());
    }
    Ok(out)
}

/// Name -> index map of a list of unique names.
pub fn index_names(names: &[String]) -> HashMap<&str, usize> {
    names
        .iter()
        .enumerate()
        .map(|(i, n)| (n.as_str(), i))
        .collect()
}

/// One record of a GTA-UAV / UAV-VisLoc pair JSON (only the fields used here).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct PairRecord {
    /// Drone image file name.
    pub drone_img_name: String,
    /// Drone location in the metre frame (GTA-UAV).
    #[serde(default)]
    pub drone_loc_x_y: Option<[f64; 2]>,
    /// Drone location (lat, lon) (UAV-VisLoc).
    #[serde(default)]
    pub drone_loc_lat_lon: Option<[f64; 2]>,
    /// Positive tiles (IoU > 0.39).
    #[serde(default)]
    pub pair_pos_sate_img_list: Vec<String>,
    /// Weights (IoU) of the positive tiles, in list order.
    #[serde(default)]
    pub pair_pos_sate_weight_list: Vec<f64>,
    /// Positive and semi-positive tiles (not used as positives).
    #[serde(default)]
    pub pair_pos_semipos_sate_img_list: Vec<String>,
    /// Flight metadata.
    #[serde(default)]
    pub drone_metadata: Option<DroneMetadata>,
}

/// The `drone_metadata` object (height only is used).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct DroneMetadata {
    /// Flight height.
    #[serde(default)]
    pub height: Option<f64>,
}

/// Reads a pair JSON (a list of records). Syntax errors name line and column.
pub fn read_pairs(path: &Path) -> Result<Vec<PairRecord>> {
    let text = read_text(path)?;
    serde_json::from_str(&text)
        .map_err(|e| Error::line(path, e.line(), format!("column {}: {e}", e.column())))
}

/// GTA-UAV tile name `{z}_{offset}_{x}_{y}.png` -> (zoom, x, y).
pub fn parse_gta_tile_name(name: &str) -> Option<(u32, u32, u32)> {
    let stem = name.rsplit('/').next()?;
    let stem = stem.strip_suffix(".png").unwrap_or(stem);
    let mut it = stem.split('_');
    let z = it.next()?.parse().ok()?;
    let off: u32 = it.next()?.parse().ok()?;
    let x = it.next()?.parse().ok()?;
    let y = it.next()?.parse().ok()?;
    if it.next().is_some() || off != 0 {
        return None;
    }
    Some((z, x, y))
}

/// Satellite pixels covered by a tile at zoom 0 (`24576 / 2^z` at zoom z).
pub const GTA_TILE_SATE_PX_Z0: f64 = 24576.0;
/// Metres per satellite pixel in the GTA-UAV metre frame.
pub const GTA_METRES_PER_SATE_PX: f64 = 0.45;
/// Largest zoom level accepted in tile names.
const GTA_MAX_ZOOM: u32 = 30;

/// Centre of a GTA-UAV tile in the metre frame:
/// `0.45 * (24576 / 2^z) * (x + 0.5, y + 0.5)`.
pub fn gta_tile_center(z: u32, x: u32, y: u32) -> Option<[f64; 2]> {
    if z > GTA_MAX_ZOOM {
        return None;
    }
    let tile = GTA_TILE_SATE_PX_Z0 / f64::from(1u32 << z);
    Some([
        GTA_METRES_PER_SATE_PX * tile * (f64::from(x) + 0.5),
        GTA_METRES_PER_SATE_PX * tile * (f64::from(y) + 0.5),
    ])
}

/// Gallery locations from GTA-UAV tile names; errors on the first name that
/// does not follow the scheme.
pub fn gta_gallery_locations(names: &[String]) -> Result<Vec<[f64; 2]>> {
    names
        .iter()
        .map(|n| {
            parse_gta_tile_name(n)
                .and_then(|(z, x, y)| gta_tile_center(z, x, y))
                .ok_or_else(|| {
                    Error::invalid(format!(
                        "'{n}' is not a GTA-UAV tile name {{z}}_0_{{x}}_{{y}}.png"
                    ))
                })
        })
        .collect()
}

/// Web Mercator (slippy map) tile name `{z}/{x}/{y}.png` -> (zoom, x, y).
pub fn parse_web_mercator_tile_name(name: &str) -> Option<(u32, u32, u32)> {
    let stem = name.strip_suffix(".png").unwrap_or(name);
    let parts: Vec<&str> = stem.rsplitn(4, '/').collect();
    let [y, x, z, ..] = parts.as_slice() else {
        return None;
    };
    Some((z.parse().ok()?, x.parse().ok()?, y.parse().ok()?))
}

/// Zoom level of a tile name in the GTA-UAV (`{z}_0_{x}_{y}.png`) or Web
/// Mercator (`{z}/{x}/{y}.png`) scheme. UAV-VisLoc names
/// (`{area}_{z}_{x:03}_{y:03}.png`) are not read: `01_0_000_000.png` is also
/// a valid GTA-UAV name, so their zoom comes from the tile index.
pub fn tile_name_zoom(name: &str) -> Option<u32> {
    parse_gta_tile_name(name)
        .or_else(|| parse_web_mercator_tile_name(name))
        .map(|(z, _, _)| z)
}

/// One gallery tile of a skyloc-dataset tile index (`tiles.json`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct TileIndexEntry {
    /// File name relative to the tile folder (the gallery name).
    pub name: String,
    /// Zoom level.
    pub zoom: u32,
    /// Tile centre in the dataset's loc frame (the frame of `drone_loc_x_y`).
    pub center_loc: [f64; 2],
    /// Tile centre `[lon, lat]` (degrees), when the map CRS converts to it.
    #[serde(default)]
    pub center_lon_lat: Option<[f64; 2]>,
}

#[derive(Deserialize)]
struct TileIndexFile {
    tiles: Vec<TileIndexEntry>,
}

/// Reads the gallery tiles of a skyloc-dataset `tiles.json` (any scheme:
/// GTA-UAV, UAV-VisLoc, Web Mercator), keyed by name. Other fields of the
/// index are ignored; a duplicate name, a non-finite centre or an empty
/// list is an error naming the file.
pub fn read_tile_index(path: &Path) -> Result<HashMap<String, TileIndexEntry>> {
    let text = read_text(path)?;
    let file: TileIndexFile = serde_json::from_str(&text)
        .map_err(|e| Error::line(path, e.line(), format!("column {}: {e}", e.column())))?;
    let mut out = HashMap::with_capacity(file.tiles.len());
    for t in file.tiles {
        let finite = t.center_loc.iter().all(|v| v.is_finite())
            && t.center_lon_lat
                .is_none_or(|ll| ll.iter().all(|v| v.is_finite()));
        if !finite {
            return Err(Error::file(
                path,
                format!("tile '{}' has a non-finite centre", t.name),
            ));
        }
        let name = t.name.clone();
        if out.insert(name.clone(), t).is_some() {
            return Err(Error::file(path, format!("duplicate tile '{name}'")));
        }
    }
    if out.is_empty() {
        return Err(Error::file(path, "the tile index lists no tiles"));
    }
    Ok(out)
}

/// Reads `name,x,y` rows (optional header line whose x is not a number).
/// Errors name the line (malformed, non-finite, duplicate).
pub fn read_locations_csv(path: &Path) -> Result<HashMap<String, [f64; 2]>> {
    let text = read_text(path)?;
    let mut out = HashMap::new();
    for (i, line) in text.lines().enumerate() {
        let l = line.trim();
        if l.is_empty() {
            continue;
        }
        let f: Vec<&str> = l.split(',').map(str::trim).collect();
        let [name, x, y] = f.as_slice() else {
            return Err(Error::line(path, i + 1, "expected name,x,y"));
        };
        let (Ok(x), Ok(y)) = (x.parse::<f64>(), y.parse::<f64>()) else {
            if i == 0 {
                continue; // header
            }
            return Err(Error::line(path, i + 1, "x or y is not a number"));
        };
        if !x.is_finite() || !y.is_finite() {
            return Err(Error::line(path, i + 1, "x or y is not finite"));
        }
        if out.insert((*name).to_string(), [x, y]).is_some() {
            return Err(Error::line(path, i + 1, format!("duplicate name '{name}'")));
        }
    }
    Ok(out)
}

/// A ranked-list file: one line per query, `query g1 g2 ...` (whitespace
/// separated, best first). Returns (query name, ranked gallery indices).
/// Errors (naming the line) on unknown or repeated gallery names and on
/// repeated query names.
pub fn read_ranked_lists(
    path: &Path,
    gallery: &HashMap<&str, usize>,
) -> Result<Vec<(String, Vec<usize>)>> {
    let text = read_text(path)?;
    let mut out = Vec::new();
    let mut seen_q = HashMap::new();
    for (i, line) in text.lines().enumerate() {
        let mut it = line.split_whitespace();
        let Some(q) = it.next() else { continue };
        if let Some(first) = seen_q.insert(q.to_string(), i + 1) {
            return Err(Error::line(
                path,
                i + 1,
                format!("query '{q}' repeated (line {first})"),
            ));
        }
        let mut seen = std::collections::HashSet::new();
        let mut ranked = Vec::new();
        for g in it {
            let Some(&idx) = gallery.get(g) else {
                return Err(Error::line(
                    path,
                    i + 1,
                    format!("unknown gallery name '{g}'"),
                ));
            };
            if !seen.insert(idx) {
                return Err(Error::line(
                    path,
                    i + 1,
                    format!("gallery name '{g}' repeated"),
                ));
            }
            ranked.push(idx);
        }
        out.push((q.to_string(), ranked));
    }
    Ok(out)
}

/// A retrieval task resolved against name lists: which descriptor row each
/// query is, its positives (gallery indices), location and height.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedQueries {
    /// Descriptor row of each query.
    pub rows: Vec<usize>,
    /// Query names.
    pub names: Vec<String>,
    /// Positive gallery indices per query.
    pub positives: Vec<Vec<usize>>,
    /// Query locations (x, y) when the JSON has them.
    pub locations: Option<Vec<[f64; 2]>>,
    /// Query locations `[lon, lat]` (degrees) when the JSON has
    /// `drone_loc_lat_lon` (UAV-VisLoc) for every query.
    pub lon_lats: Option<Vec<[f64; 2]>>,
    /// Per query, the gallery index of its best positive: the largest
    /// `pair_pos_sate_weight_list` entry (first listed on ties), or the first
    /// listed positive when the record has no weight per positive.
    pub best_positive: Vec<usize>,
    /// Flight heights when the JSON has them.
    pub heights: Option<Vec<f64>>,
    /// Records skipped because they have no positive (not queries).
    pub skipped_without_positive: usize,
}

/// Resolves pair records against query and gallery names. Records without
/// positives are skipped (counted); an unknown query or positive name is an
/// error naming the JSON file and record.
pub fn resolve_pairs(
    json_path: &Path,
    records: &[PairRecord],
    query_names: &HashMap<&str, usize>,
    gallery_names: &HashMap<&str, usize>,
) -> Result<ResolvedQueries> {
    let mut r = ResolvedQueries {
        rows: Vec::new(),
        names: Vec::new(),
        positives: Vec::new(),
        locations: Some(Vec::new()),
        lon_lats: Some(Vec::new()),
        best_positive: Vec::new(),
        heights: Some(Vec::new()),
        skipped_without_positive: 0,
    };
    let mut seen = HashMap::new();
    for (i, rec) in records.iter().enumerate() {
        if rec.pair_pos_sate_img_list.is_empty() {
            r.skipped_without_positive += 1;
            continue;
        }
        let err = |m: String| {
            Error::file(
                json_path,
                format!("record {i} ('{}'): {m}", rec.drone_img_name),
            )
        };
        if let Some(first) = seen.insert(rec.drone_img_name.as_str(), i) {
            return Err(err(format!(
                "duplicate drone image (first in record {first})"
            )));
        }
        let Some(&row) = query_names.get(rec.drone_img_name.as_str()) else {
            return Err(err("drone image not in the query name list".into()));
        };
        let pos = rec
            .pair_pos_sate_img_list
            .iter()
            .map(|p| {
                gallery_names
                    .get(p.as_str())
                    .copied()
                    .ok_or_else(|| err(format!("positive '{p}' not in the gallery name list")))
            })
            .collect::<Result<Vec<_>>>()?;
        let weights = &rec.pair_pos_sate_weight_list;
        let mut best = 0;
        if weights.len() == pos.len() {
            for (j, w) in weights.iter().enumerate() {
                if *w > weights[best] {
                    best = j;
                }
            }
        }
        r.best_positive.push(pos[best]);
        r.rows.push(row);
        r.names.push(rec.drone_img_name.clone());
        r.positives.push(pos);
        match (&mut r.lon_lats, rec.drone_loc_lat_lon) {
            (Some(l), Some([lat, lon])) => l.push([lon, lat]),
            (l, _) => *l = None,
        }
        match (&mut r.locations, rec.drone_loc_x_y) {
            (Some(l), Some(xy)) => l.push(xy),
            (l, _) => *l = None,
        }
        match (
            &mut r.heights,
            rec.drone_metadata.as_ref().and_then(|m| m.height),
        ) {
            (Some(h), Some(v)) => h.push(v),
            (h, _) => *h = None,
        }
    }
    if r.rows.is_empty() {
        return Err(Error::file(
            json_path,
            "no record with a positive: empty query set",
        ));
    }
    Ok(r)
}

/// Selects rows of a descriptor matrix.
pub fn select_rows(m: &NpyMatrix, rows: &[usize]) -> Result<Vec<f32>> {
    let mut out = Vec::with_capacity(rows.len() * m.cols);
    for &r in rows {
        let row = m
            .data
            .get(r * m.cols..(r + 1) * m.cols)
            .ok_or_else(|| Error::invalid(format!("row {r} outside the matrix of {}", m.rows)))?;
        out.extend_from_slice(row);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn f16_encoding_round_trips_every_value_and_rounds_to_nearest_even() {
        // Every finite f16 survives f16 -> f32 -> f16.
        for h in 0u16..=u16::MAX {
            let v = f16_to_f32(h);
            if v.is_nan() {
                assert!(f16_to_f32(f32_to_f16(v)).is_nan());
                continue;
            }
            assert_eq!(f32_to_f16(v), h, "{h:#06x} ({v})");
        }
        // Against the nearest representable value, computed independently:
        // between neighbours a < b, below the midpoint goes to a, above to b,
        // the midpoint to the one with an even mantissa.
        for h in 0x0000u16..0x7bff {
            let (a, b) = (f64::from(f16_to_f32(h)), f64::from(f16_to_f32(h + 1)));
            let mid = (a + b) / 2.0;
            let even = if h % 2 == 0 { h } else { h + 1 };
            assert_eq!(f32_to_f16(((a + mid) / 2.0) as f32), h);
            assert_eq!(f32_to_f16(((mid + b) / 2.0) as f32), h + 1);
            if (mid as f32) as f64 == mid {
                assert_eq!(f32_to_f16(mid as f32), even, "midpoint of {h:#06x}");
            }
        }
        assert_eq!(f32_to_f16(1e6), 0x7c00);
        assert_eq!(f32_to_f16(-1e6), 0xfc00);
        assert_eq!(f32_to_f16(1e-9), 0);
        assert_eq!(f32_to_f16(-0.0), 0x8000);
        let m = parse_npy(&encode_npy_f16(2, 2, &[1.0, -2.0, 0.1, 3.0])).unwrap();
        assert_eq!((m.rows, m.cols), (2, 2));
        assert_eq!(m.data[..2], [1.0, -2.0]);
        assert!((m.data[2] - 0.1).abs() < 1e-4);
    }

    #[test]
    fn npy_f32_roundtrip_and_f16() {
        let data = [1.0f32, -2.5, 3.25, 0.0, 1e-3, 7.0];
        let b = encode_npy_f32(3, 2, &data);
        let m = parse_npy(&b).unwrap();
        assert_eq!((m.rows, m.cols), (3, 2));
        assert_eq!(m.data, data);
        // f16 <f2 by hand: 1.0 = 0x3c00, -2.0 = 0xc000, 0.5 = 0x3800, 65504 = 0x7bff,
        // smallest subnormal 2^-24 = 0x0001.
        let header = "{'descr': '<f2', 'fortran_order': False, 'shape': (5,), }";
        let mut f = Vec::new();
        f.extend_from_slice(NPY_MAGIC);
        f.extend_from_slice(&[1, 0]);
        f.extend_from_slice(&(header.len() as u16).to_le_bytes());
        f.extend_from_slice(header.as_bytes());
        for h in [0x3c00u16, 0xc000, 0x3800, 0x7bff, 0x0001] {
            f.extend_from_slice(&h.to_le_bytes());
        }
        let m = parse_npy(&f).unwrap();
        assert_eq!(m.data, vec![1.0, -2.0, 0.5, 65504.0, 2f32.powi(-24)]);
        // NaN f16 rejected
        let n = f.len();
        f[n - 2..].copy_from_slice(&0x7e00u16.to_le_bytes());
        assert!(parse_npy(&f).unwrap_err().contains("not finite"));
        // truncated body
        assert!(parse_npy(&b[..b.len() - 1]).is_err());
        // wrong dtype
        let bad = String::from_utf8_lossy(&b).replace("<f4", "<f8");
        assert!(parse_npy(bad.as_bytes()).is_err());
    }

    #[test]
    fn f16_conversion_exhaustive_against_formula() {
        for h in 0u16..=u16::MAX {
            let v = f16_to_f32(h);
            let exp = (h >> 10) & 0x1f;
            let man = f64::from(h & 0x3ff);
            let sign = if h >> 15 == 1 { -1.0 } else { 1.0 };
            let want = match exp {
                0 => sign * man * 2f64.powi(-24),
                0x1f => {
                    if man == 0.0 {
                        sign * f64::INFINITY
                    } else {
                        assert!(v.is_nan());
                        continue;
                    }
                }
                e => sign * (1.0 + man / 1024.0) * 2f64.powi(i32::from(e) - 15),
            };
            assert_eq!(f64::from(v), want, "h={h:#x}");
        }
    }

    fn fuzz_cases() -> u32 {
        std::env::var("SKYLOC_FUZZ_CASES")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(512)
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: fuzz_cases(), ..ProptestConfig::default() })]
        #[test]
        fn fuzz_npy_no_panic(
            flips in proptest::collection::vec((0usize..200, any::<u8>()), 0..6),
            cut in 0usize..200,
            random in proptest::collection::vec(any::<u8>(), 0..120),
        ) {
            let mut b = encode_npy_f32(2, 3, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
            for (i, v) in flips { if let Some(x) = b.get_mut(i) { *x = v; } }
            b.truncate(cut.max(1));
            let _ = parse_npy(&b);
            let _ = parse_npy(&random);
            let mut r2 = NPY_MAGIC.to_vec();
            r2.extend_from_slice(&random);
            let _ = parse_npy(&r2);
        }
    }

    #[test]
    fn gta_tiles() {
        assert_eq!(parse_gta_tile_name("6_0_12_34.png"), Some((6, 12, 34)));
        assert_eq!(parse_gta_tile_name("6_1_12_34.png"), None);
        assert_eq!(parse_gta_tile_name("x_0_12_34.png"), None);
        // z = 4: tile = 1536 sate px = 691.2 m; (0, 0) centre at 345.6 m.
        let c = gta_tile_center(4, 0, 0).unwrap();
        assert!((c[0] - 345.6).abs() < 1e-9 && (c[1] - 345.6).abs() < 1e-9);
        let c = gta_tile_center(7, 3, 1).unwrap();
        assert!((c[0] - 86.4 * 3.5).abs() < 1e-9 && (c[1] - 86.4 * 1.5).abs() < 1e-9);
    }

    #[test]
    fn text_inputs_name_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("names.txt");
        std::fs::write(&p, "a\nb\na\n").unwrap();
        let e = read_names(&p).unwrap_err().to_string();
        assert!(e.contains("names.txt:3") && e.contains("duplicate"), "{e}");
        std::fs::write(&p, "a\n\nb\n").unwrap();
        assert!(read_names(&p).unwrap_err().to_string().contains(":2"));
        std::fs::write(&p, "a\nb\n\n").unwrap();
        assert_eq!(read_names(&p).unwrap(), vec!["a", "b"]);
        let c = dir.path().join("loc.csv");
        std::fs::write(&c, "name,x,y\nt1,1,2\nt2,3,oops\n").unwrap();
        assert!(
            read_locations_csv(&c)
                .unwrap_err()
                .to_string()
                .contains("loc.csv:3")
        );
        let names = vec!["g0".to_string(), "g1".to_string()];
        let gi = index_names(&names);
        let r = dir.path().join("ranked.txt");
        std::fs::write(&r, "q1 g1 g0\nq2 g1 gX\n").unwrap();
        assert!(
            read_ranked_lists(&r, &gi)
                .unwrap_err()
                .to_string()
                .contains("ranked.txt:2")
        );
        let j = dir.path().join("pairs.json");
        std::fs::write(
            &j,
            "[{\"drone_img_name\": \"q\",\n \"pair_pos_sate_img_list\": [1]}]",
        )
        .unwrap();
        assert!(
            read_pairs(&j)
                .unwrap_err()
                .to_string()
                .contains("pairs.json:2")
        );
    }

    #[test]
    fn resolve_pairs_rules() {
        let j = Path::new("t.json");
        let recs: Vec<PairRecord> = serde_json::from_str(
            r#"[{"drone_img_name":"q0","drone_loc_x_y":[1,2],"pair_pos_sate_img_list":["g1"],
                 "pair_pos_semipos_sate_img_list":["g1","g0"],"drone_metadata":{"height":150}},
                {"drone_img_name":"q1","drone_loc_x_y":[3,4],"pair_pos_sate_img_list":[]},
                {"drone_img_name":"q2","drone_loc_x_y":[5,6],"pair_pos_sate_img_list":["g0","g1"],"drone_metadata":{"height":250}}]"#,
        )
        .unwrap();
        let qn: Vec<String> = ["q2", "q1", "q0"].iter().map(|s| s.to_string()).collect();
        let gn: Vec<String> = ["g0", "g1"].iter().map(|s| s.to_string()).collect();
        let r = resolve_pairs(j, &recs, &index_names(&qn), &index_names(&gn)).unwrap();
        assert_eq!(r.rows, vec![2, 0]);
        assert_eq!(r.positives, vec![vec![1], vec![0, 1]]);
        assert_eq!(r.skipped_without_positive, 1);
        assert_eq!(r.locations, Some(vec![[1.0, 2.0], [5.0, 6.0]]));
        assert_eq!(r.heights, Some(vec![150.0, 250.0]));
        let gn1 = vec!["g0".to_string()];
        let e = resolve_pairs(j, &recs, &index_names(&qn), &index_names(&gn1)).unwrap_err();
        assert!(e.to_string().contains("record 0"));
    }
}

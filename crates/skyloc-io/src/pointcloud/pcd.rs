//! Point Cloud Library PCD (v0.5 and v0.7): ascii, binary and
//! binary_compressed (LZF, column-major).
//!
//! Header keys (`VERSION FIELDS SIZE TYPE COUNT WIDTH HEIGHT VIEWPOINT
//! POINTS DATA`, `#` comments) may come in any order before `DATA`; `COUNT`
//! defaults to 1, `POINTS` to `WIDTH * HEIGHT` (a mismatch is an error).
//! Recognised fields:
//!
//! | attribute | fields |
//! |---|---|
//! | position | `x y z` |
//! | colour | `rgb` / `rgba` (one 32-bit value, bytes `b g r a` little-endian, type `F` or `U`), or `r g b` / `red green blue` |
//! | normal | `normal_x normal_y normal_z` (or `nx ny nz`) |
//! | intensity | `intensity` |
//! | classification | `classification` |
//!
//! Other fields (`curvature`, `label`, `_` padding, descriptors with
//! `COUNT > 1`, ...) are skipped. A field of `COUNT > 1` used for an
//! attribute contributes its first value.
//!
//! Organised clouds (`HEIGHT > 1`) are read row by row; their invalid points
//! stay NaN (they are not dropped: the point index keeps the image layout;
//! [`PointCloud::bounds`] ignores non-finite points).
//!
//! In ASCII, an `rgb`/`rgba` value of type `F` written as an integer is taken
//! as the packed 32-bit value (what PCL writes), one with a decimal point or
//! exponent as the float whose bits hold the packed value (older files).
//!
//! Writing produces v0.7 ascii or binary with fields `x y z` (`F 4` or
//! `F 8` by [`Precision`]), then, when present, `rgb` (`F 4`, packed with
//! alpha 255, like PCL; written as an integer in ASCII, like PCL),
//! `normal_x normal_y normal_z` and `intensity` (`F 4`), `classification`
//! (`U 1`). Colours keep 8 bits per channel.

use super::PointCloud;
use super::io::{
    self, ALL_ROLES, ColorSource, Columns, Field, Has, Kind, Layout, ROLES, Record, Role, Tokens,
    is_blank, parse_f32, parse_f64, set_role, show,
};
use super::ply::Precision;
use crate::{Location, ParseError};
use std::io::Write;

/// How a PCD file encodes its data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PcdEncoding {
    /// Text, one point per line.
    Ascii,
    /// Uncompressed binary, one record per point (the default).
    #[default]
    Binary,
}

/// Longest header (bytes) searched for the `DATA` line.
const MAX_HEADER: usize = 1 << 20;
/// LZF cannot expand data more than this many times (a 2-byte back
/// reference yields at most 264 bytes); larger claims are rejected before
/// allocating.
const LZF_MAX_RATIO: u64 = 132;
/// Size of the compressed-block header (compressed size, uncompressed size).
const COMPRESSED_HEADER: usize = 8;

/// True when `bytes` start like a PCD header (`# .PCD`, or comments then a
/// `VERSION`/`FIELDS` keyword).
pub(crate) fn looks_like_pcd(bytes: &[u8]) -> bool {
    const SNIFF_LINES: usize = 16;
    if bytes.starts_with(b"# .PCD") {
        return true;
    }
    for line in bytes.split(|&b| b == b'\n').take(SNIFF_LINES) {
        let line = line.trim_ascii_start();
        if line.is_empty() || line.starts_with(b"#") {
            continue;
        }
        return line.starts_with(b"VERSION ") || line.starts_with(b"FIELDS ");
    }
    false
}

#[derive(Debug, Clone, PartialEq)]
struct PcdField {
    name: String,
    size: usize,
    kind: Kind,
    count: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Data {
    Ascii,
    Binary,
    Compressed,
}

#[derive(Debug, Clone, PartialEq)]
struct Header {
    fields: Vec<PcdField>,
    points: u64,
    data: Data,
    data_start: usize,
    data_line: u64,
}

fn kind_of(ty: &str, size: usize) -> Option<Kind> {
    Some(match (ty, size) {
        ("F", 4) => Kind::F32,
        ("F", 8) => Kind::F64,
        ("I", 1) => Kind::I8,
        ("I", 2) => Kind::I16,
        ("I", 4) => Kind::I32,
        ("I", 8) => Kind::I64,
        ("U", 1) => Kind::U8,
        ("U", 2) => Kind::U16,
        ("U", 4) => Kind::U32,
        ("U", 8) => Kind::U64,
        _ => return None,
    })
}

fn parse_header(bytes: &[u8]) -> Result<Header, ParseError> {
    let mut pos = 0usize;
    let mut line_no = 0u64;
    let mut names: Option<Vec<String>> = None;
    let mut sizes: Option<(Vec<usize>, u64)> = None;
    let mut types: Option<(Vec<String>, u64)> = None;
    let mut counts: Option<(Vec<usize>, u64)> = None;
    let mut width: Option<u64> = None;
    let mut height: Option<u64> = None;
    let mut points: Option<(u64, u64)> = None;
    loop {
        let rest = bytes.get(pos..).unwrap_or_default();
        if rest.is_empty() || pos > MAX_HEADER {
            return Err(ParseError::new(
                Location::Byte(pos as u64),
                "PCD header has no DATA line",
            ));
        }
        let len = rest.iter().position(|&b| b == b'\n');
        let raw = rest.get(..len.unwrap_or(rest.len())).unwrap_or_default();
        line_no += 1;
        pos += raw.len() + usize::from(len.is_some());
        let at = Location::Line(line_no);
        let line = std::str::from_utf8(raw)
            .map_err(|_| ParseError::new(at, "PCD header line is not ASCII text"))?;
        let mut words = line.split_ascii_whitespace();
        let Some(key) = words.next() else {
            continue;
        };
        if key.starts_with('#') {
            continue;
        }
        let values: Vec<&str> = words.collect();
        let number = |v: &[&str]| -> Result<u64, ParseError> {
            match v {
                [one] => one
                    .parse::<u64>()
                    .map_err(|_| ParseError::new(at, format!("{key}: invalid number `{one}`"))),
                _ => Err(ParseError::new(at, format!("{key}: expected one number"))),
            }
        };
        let list = |v: &[&str]| -> Result<Vec<usize>, ParseError> {
            v.iter()
                .map(|s| {
                    s.parse::<usize>()
                        .map_err(|_| ParseError::new(at, format!("{key}: invalid number `{s}`")))
                })
                .collect()
        };
        match key.to_ascii_uppercase().as_str() {
            "VERSION" => {}
            "FIELDS" | "COLUMNS" => names = Some(values.iter().map(|s| s.to_string()).collect()),
            "SIZE" => sizes = Some((list(&values)?, line_no)),
            "TYPE" => {
                types = Some((
                    values.iter().map(|s| s.to_ascii_uppercase()).collect(),
                    line_no,
                ))
            }
            "COUNT" => counts = Some((list(&values)?, line_no)),
            "WIDTH" => width = Some(number(&values)?),
            "HEIGHT" => height = Some(number(&values)?),
            "POINTS" => points = Some((number(&values)?, line_no)),
            "VIEWPOINT" => {
                const VIEWPOINT_VALUES: usize = 7;
                if values.len() != VIEWPOINT_VALUES
                    || values.iter().any(|v| parse_f64(v.as_bytes()).is_none())
                {
                    return Err(ParseError::new(
                        at,
                        "VIEWPOINT: expected 7 numbers (tx ty tz qw qx qy qz)",
                    ));
                }
            }
            "DATA" => {
                let data = match values.first().map(|s| s.to_ascii_lowercase()).as_deref() {
                    Some("ascii") => Data::Ascii,
                    Some("binary") => Data::Binary,
                    Some("binary_compressed") => Data::Compressed,
                    other => {
                        return Err(ParseError::new(
                            at,
                            format!("unknown DATA encoding `{}`", other.unwrap_or("")),
                        ));
                    }
                };
                let names =
                    names.ok_or_else(|| ParseError::new(at, "PCD header has no FIELDS line"))?;
                let n = names.len();
                let (sizes, size_line) =
                    sizes.ok_or_else(|| ParseError::new(at, "PCD header has no SIZE line"))?;
                let (types, type_line) =
                    types.ok_or_else(|| ParseError::new(at, "PCD header has no TYPE line"))?;
                let (counts, count_line) = counts.unwrap_or((vec![1; n], line_no));
                for (what, len, l) in [
                    ("SIZE", sizes.len(), size_line),
                    ("TYPE", types.len(), type_line),
                    ("COUNT", counts.len(), count_line),
                ] {
                    if len != n {
                        return Err(ParseError::new(
                            Location::Line(l),
                            format!("{what} has {len} entries for {n} fields"),
                        ));
                    }
                }
                let mut fields = Vec::with_capacity(n);
                for (((name, &size), ty), &count) in
                    names.iter().zip(&sizes).zip(&types).zip(&counts)
                {
                    let kind = kind_of(ty, size).ok_or_else(|| {
                        ParseError::new(
                            Location::Line(type_line),
                            format!("field `{name}`: unsupported TYPE {ty} with SIZE {size}"),
                        )
                    })?;
                    if count == 0 {
                        return Err(ParseError::new(
                            Location::Line(count_line),
                            format!("field `{name}`: COUNT must be at least 1"),
                        ));
                    }
                    fields.push(PcdField {
                        name: name.clone(),
                        size,
                        kind,
                        count,
                    });
                }
                let organised = match (width, height) {
                    (Some(w), Some(h)) => Some(
                        w.checked_mul(h)
                            .ok_or_else(|| ParseError::new(at, "WIDTH * HEIGHT overflows"))?,
                    ),
                    (Some(w), None) => Some(w),
                    _ => None,
                };
                let points = match (points, organised) {
                    (Some((p, l)), Some(wh)) if p != wh => {
                        return Err(ParseError::new(
                            Location::Line(l),
                            format!("POINTS {p} does not match WIDTH * HEIGHT = {wh}"),
                        ));
                    }
                    (Some((p, _)), _) => p,
                    (None, Some(wh)) => wh,
                    (None, None) => {
                        return Err(ParseError::new(
                            at,
                            "PCD header has no POINTS or WIDTH line",
                        ));
                    }
                };
                return Ok(Header {
                    fields,
                    points,
                    data,
                    data_start: pos,
                    data_line: line_no + 1,
                });
            }
            _ => {
                return Err(ParseError::new(
                    at,
                    format!("unknown PCD header keyword `{}`", show(key.as_bytes())),
                ));
            }
        }
    }
}

/// The role a column name gives.
fn role_of(name: &str) -> Option<Role> {
    Some(match name.to_ascii_lowercase().as_str() {
        "x" => Role::X,
        "y" => Role::Y,
        "z" => Role::Z,
        "rgb" | "rgba" => Role::Packed,
        "r" | "red" => Role::R,
        "g" | "green" => Role::G,
        "b" | "blue" => Role::B,
        "normal_x" | "nx" => Role::Nx,
        "normal_y" | "ny" => Role::Ny,
        "normal_z" | "nz" => Role::Nz,
        "intensity" => Role::Intensity,
        "classification" => Role::Class,
        _ => return None,
    })
}

/// The field index of each role; incomplete triples dropped, packed colour
/// preferred over channels.
fn assign_roles(fields: &[PcdField]) -> Result<[Option<usize>; ROLES], ParseError> {
    let mut slots = [None; ROLES];
    for (i, f) in fields.iter().enumerate() {
        if let Some(role) = role_of(&f.name) {
            if role == Role::Packed && f.size != 4 {
                continue;
            }
            slots[role as usize].get_or_insert(i);
        }
    }
    for (axis, role) in [("x", Role::X), ("y", Role::Y), ("z", Role::Z)] {
        if slots[role as usize].is_none() {
            return Err(ParseError::new(
                Location::File,
                format!("PCD file has no `{axis}` field"),
            ));
        }
    }
    let packed = slots[Role::Packed as usize].is_some();
    for (group, drop) in [
        ([Role::R, Role::G, Role::B], packed),
        ([Role::Nx, Role::Ny, Role::Nz], false),
    ] {
        if drop || group.iter().any(|r| slots[*r as usize].is_none()) {
            for r in group {
                slots[r as usize] = None;
            }
        }
    }
    Ok(slots)
}

fn has_of(slots: &[Option<usize>; ROLES]) -> Has {
    Has {
        colors: slots[Role::Packed as usize].is_some() || slots[Role::R as usize].is_some(),
        intensity: slots[Role::Intensity as usize].is_some(),
        normals: slots[Role::Nx as usize].is_some(),
        class: slots[Role::Class as usize].is_some(),
    }
}

/// Parse a PCD file held in memory.
pub fn read_bytes(bytes: &[u8]) -> Result<PointCloud, ParseError> {
    let header = parse_header(bytes)?;
    let slots = assign_roles(&header.fields)?;
    if header.points == 0 {
        return Ok(Columns::new(has_of(&slots)).into_cloud(None));
    }
    match header.data {
        Data::Ascii => read_ascii(bytes, &header, &slots),
        Data::Binary => read_binary(bytes, &header, &slots),
        Data::Compressed => read_compressed(bytes, &header, &slots),
    }
}

fn record_size(fields: &[PcdField]) -> u128 {
    fields
        .iter()
        .map(|f| f.size as u128 * f.count as u128)
        .sum()
}

/// The layout of the attribute fields given each field's (base, step).
fn layout(
    fields: &[PcdField],
    slots: &[Option<usize>; ROLES],
    place: impl Fn(usize) -> (usize, usize),
) -> Option<Layout> {
    let field = |role: Role| -> Option<Field> {
        let i = slots[role as usize]?;
        let f = fields.get(i)?;
        let (base, step) = place(i);
        Some(Field {
            base,
            step,
            kind: f.kind,
            big_endian: false,
        })
    };
    let color = match field(Role::Packed) {
        Some(p) => Some(ColorSource::Packed(p)),
        None => match (field(Role::R), field(Role::G), field(Role::B)) {
            (Some(r), Some(g), Some(b)) => Some(ColorSource::Channels([r, g, b])),
            _ => None,
        },
    };
    Some(Layout {
        pos: [field(Role::X)?, field(Role::Y)?, field(Role::Z)?],
        color,
        normal: match (field(Role::Nx), field(Role::Ny), field(Role::Nz)) {
            (Some(x), Some(y), Some(z)) => Some([x, y, z]),
            _ => None,
        },
        intensity: field(Role::Intensity),
        class: field(Role::Class),
    })
}

fn truncated(at: usize, what: &str, need: u128, have: usize) -> ParseError {
    ParseError::new(
        Location::Byte(at as u64),
        format!("{what} truncated: need {need} bytes, have {have}"),
    )
}

fn read_binary(
    bytes: &[u8],
    header: &Header,
    slots: &[Option<usize>; ROLES],
) -> Result<PointCloud, ParseError> {
    let start = header.data_start;
    let stride = record_size(&header.fields);
    let need = stride * u128::from(header.points);
    let have = bytes.len().saturating_sub(start);
    if need > have as u128 {
        return Err(truncated(start, "point data", need, have));
    }
    let n = header.points as usize;
    let stride = stride as usize;
    let mut offsets = Vec::with_capacity(header.fields.len());
    let mut o = 0;
    for f in &header.fields {
        offsets.push(o);
        o += f.size * f.count;
    }
    let lay = layout(&header.fields, slots, |i| {
        (start + offsets.get(i).copied().unwrap_or(0), stride)
    })
    .ok_or_else(|| ParseError::new(Location::File, "PCD file has no x/y/z field"))?;
    if !lay.fits(n, bytes.len()) {
        return Err(truncated(start, "point data", need, have));
    }
    Ok(io::decode(bytes, n, &lay))
}

fn read_compressed(
    bytes: &[u8],
    header: &Header,
    slots: &[Option<usize>; ROLES],
) -> Result<PointCloud, ParseError> {
    let start = header.data_start;
    let word = |at: usize| -> Result<u32, ParseError> {
        bytes
            .get(at..at + 4)
            .and_then(|s| <[u8; 4]>::try_from(s).ok())
            .map(u32::from_le_bytes)
            .ok_or_else(|| {
                truncated(
                    at,
                    "compressed block header",
                    4,
                    bytes.len().saturating_sub(at),
                )
            })
    };
    let compressed = word(start)? as usize;
    let uncompressed = u64::from(word(start + 4)?);
    let stride = record_size(&header.fields);
    let need = stride * u128::from(header.points);
    if u128::from(uncompressed) != need {
        return Err(ParseError::new(
            Location::Byte(start as u64 + 4),
            format!(
                "uncompressed size {uncompressed} does not match {} points of {stride} bytes",
                header.points
            ),
        ));
    }
    let body_start = start + COMPRESSED_HEADER;
    let have = bytes.len().saturating_sub(body_start);
    let body = bytes
        .get(body_start..body_start.saturating_add(compressed))
        .ok_or_else(|| truncated(body_start, "compressed data", compressed as u128, have))?;
    if uncompressed > (compressed as u64).saturating_mul(LZF_MAX_RATIO) {
        return Err(ParseError::new(
            Location::Byte(start as u64 + 4),
            format!(
                "uncompressed size {uncompressed} is impossible for {compressed} compressed bytes"
            ),
        ));
    }
    let data = lzf_decompress(body, uncompressed as usize)
        .map_err(|(at, msg)| ParseError::new(Location::Byte((body_start + at) as u64), msg))?;
    let n = header.points as usize;
    // Column-major: all values of field 0, then of field 1, ...
    let mut bases = Vec::with_capacity(header.fields.len());
    let mut o = 0usize;
    for f in &header.fields {
        bases.push(o);
        o += f.size * f.count * n;
    }
    let lay = layout(&header.fields, slots, |i| {
        let step = header.fields.get(i).map_or(0, |f| f.size * f.count);
        (bases.get(i).copied().unwrap_or(0), step)
    })
    .ok_or_else(|| ParseError::new(Location::File, "PCD file has no x/y/z field"))?;
    if !lay.fits(n, data.len()) {
        return Err(truncated(body_start, "decompressed data", need, data.len()));
    }
    Ok(io::decode(&data, n, &lay))
}

/// Decompress LZF (liblzf format) into exactly `out_len` bytes. Errors give
/// the offset into `input` and what is wrong.
pub(crate) fn lzf_decompress(input: &[u8], out_len: usize) -> Result<Vec<u8>, (usize, String)> {
    const LITERAL_MAX: u8 = 32;
    const LONG_LEN: usize = 7;
    let mut out = Vec::with_capacity(out_len);
    let mut ip = 0usize;
    while let Some(&ctrl) = input.get(ip) {
        let at = ip;
        ip += 1;
        if ctrl < LITERAL_MAX {
            let len = usize::from(ctrl) + 1;
            let lit = input
                .get(ip..ip + len)
                .ok_or_else(|| (at, "LZF literal run past the end of the input".to_string()))?;
            if out.len() + len > out_len {
                return Err((at, "LZF output exceeds the declared size".to_string()));
            }
            out.extend_from_slice(lit);
            ip += len;
        } else {
            let mut len = usize::from(ctrl >> 5);
            if len == LONG_LEN {
                let extra = *input.get(ip).ok_or_else(|| {
                    (
                        at,
                        "LZF back reference past the end of the input".to_string(),
                    )
                })?;
                len += usize::from(extra);
                ip += 1;
            }
            len += 2;
            let low = *input.get(ip).ok_or_else(|| {
                (
                    at,
                    "LZF back reference past the end of the input".to_string(),
                )
            })?;
            ip += 1;
            let dist = ((usize::from(ctrl) & 0x1f) << 8) + usize::from(low) + 1;
            if dist > out.len() {
                return Err((
                    at,
                    "LZF back reference before the start of the output".to_string(),
                ));
            }
            if out.len() + len > out_len {
                return Err((at, "LZF output exceeds the declared size".to_string()));
            }
            let from = out.len() - dist;
            if dist >= len {
                out.extend_from_within(from..from + len);
            } else {
                // Overlapping copy: byte by byte (each byte exists by then).
                for k in 0..len {
                    let b = out.get(from + k).copied().unwrap_or_default();
                    out.push(b);
                }
            }
        }
    }
    if out.len() != out_len {
        return Err((
            input.len(),
            format!(
                "LZF data decompresses to {} bytes, header says {out_len}",
                out.len()
            ),
        ));
    }
    Ok(out)
}

fn read_ascii(
    bytes: &[u8],
    header: &Header,
    slots: &[Option<usize>; ROLES],
) -> Result<PointCloud, ParseError> {
    let text = bytes.get(header.data_start..).unwrap_or_default();
    let values: u128 = header.fields.iter().map(|f| f.count as u128).sum();
    if values > text.len() as u128 {
        return Err(ParseError::new(
            Location::Line(header.data_line),
            format!(
                "{values} values per point cannot fit in {} bytes of data",
                text.len()
            ),
        ));
    }
    // One entry per token: (role, kind) for the first value of a used field.
    let mut tokens: Vec<Option<(Role, Kind)>> = Vec::new();
    for (i, f) in header.fields.iter().enumerate() {
        let role = ALL_ROLES
            .iter()
            .copied()
            .find(|r| slots[*r as usize] == Some(i));
        tokens.push(role.map(|r| (r, f.kind)));
        tokens.extend(std::iter::repeat_n(None, f.count - 1));
    }
    let names: Vec<&str> = header
        .fields
        .iter()
        .flat_map(|f| std::iter::repeat_n(f.name.as_str(), f.count))
        .collect();
    let expected = tokens.len();
    let max = usize::try_from(header.points).unwrap_or(usize::MAX);
    let parse = |line: &[u8], no: u64, cols: &mut Columns| -> Result<(), ParseError> {
        if is_blank(line) {
            return Ok(());
        }
        let mut r = Record::default();
        let mut found = 0usize;
        let mut toks = Tokens::new(line);
        loop {
            let parsed = match tokens.get(found) {
                Some(&Some((role, kind))) => {
                    let v = match role {
                        Role::Packed => toks
                            .next()
                            .map(|t| packed_value(kind, t).map(f64::from).ok_or(t)),
                        _ if kind == Kind::F32 => toks.next_f32().map(|v| v.map(f64::from)),
                        _ => toks.next_f64(),
                    };
                    match v {
                        None => break,
                        Some(Ok(v)) => {
                            set_role(&mut r, role, kind, v);
                            true
                        }
                        Some(Err(tok)) => {
                            return Err(ParseError::new(
                                Location::Line(no),
                                format!(
                                    "invalid number `{}` for field `{}`",
                                    show(tok),
                                    names.get(found).copied().unwrap_or("")
                                ),
                            ));
                        }
                    }
                }
                _ => toks.next().is_some(),
            };
            if !parsed {
                break;
            }
            found += 1;
        }
        if found != expected {
            return Err(io::count_error(no, expected, found));
        }
        cols.push(&r);
        Ok(())
    };
    let cols = io::parse_lines(text, header.data_line, has_of(slots), max, parse)?;
    if (cols.len() as u64) < header.points {
        return Err(ParseError::new(
            Location::Line(header.data_line + io::count_newlines(text)),
            format!("data ends after {} of {} points", cols.len(), header.points),
        ));
    }
    Ok(cols.into_cloud(None))
}

/// The packed 32-bit colour of an ASCII `rgb` token.
fn packed_value(kind: Kind, tok: &[u8]) -> Option<u32> {
    let integer = !tok.is_empty() && tok.iter().all(u8::is_ascii_digit);
    if kind == Kind::F32 && !integer {
        return parse_f32(tok).map(f32::to_bits);
    }
    let v = std::str::from_utf8(tok).ok()?.parse::<u64>().ok()?;
    // Values beyond 32 bits keep their low 32 bits (as a C cast would).
    Some(v as u32)
}

/// Write `cloud` as PCD v0.7 (see the module documentation for fields).
/// A cloud whose attributes do not have one entry per point is an
/// `InvalidInput` error.
pub fn write<W: Write + ?Sized>(
    w: &mut W,
    cloud: &PointCloud,
    encoding: PcdEncoding,
    precision: Precision,
) -> std::io::Result<()> {
    io::check_cloud(cloud)?;
    let pos_size = match precision {
        Precision::F32 => 4,
        Precision::F64 => 8,
    };
    let mut fields: Vec<(&str, usize, char)> = vec![
        ("x", pos_size, 'F'),
        ("y", pos_size, 'F'),
        ("z", pos_size, 'F'),
    ];
    if cloud.colors.is_some() {
        fields.push(("rgb", 4, 'F'));
    }
    if cloud.normals.is_some() {
        fields.extend([
            ("normal_x", 4, 'F'),
            ("normal_y", 4, 'F'),
            ("normal_z", 4, 'F'),
        ]);
    }
    if cloud.intensity.is_some() {
        fields.push(("intensity", 4, 'F'));
    }
    if cloud.classification.is_some() {
        fields.push(("classification", 1, 'U'));
    }
    let join = |f: &dyn Fn(&(&str, usize, char)) -> String| {
        fields.iter().map(f).collect::<Vec<_>>().join(" ")
    };
    let n = cloud.len();
    let head = format!(
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {}\nSIZE {}\nTYPE {}\n\
COUNT {}\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {}\n",
        join(&|f| f.0.to_string()),
        join(&|f| f.1.to_string()),
        join(&|f| f.2.to_string()),
        join(&|_| "1".to_string()),
        match encoding {
            PcdEncoding::Ascii => "ascii",
            PcdEncoding::Binary => "binary",
        }
    );
    w.write_all(head.as_bytes())?;
    let encode = |range: std::ops::Range<usize>, buf: &mut Vec<u8>| {
        for i in range {
            encode_point(cloud, i, encoding, precision, buf);
        }
    };
    io::write_chunked(w, n, io::POINT_CHUNK, encode)
}

#[inline]
fn encode_point(
    cloud: &PointCloud,
    i: usize,
    encoding: PcdEncoding,
    precision: Precision,
    buf: &mut Vec<u8>,
) {
    let p = cloud.positions.get(i).copied().unwrap_or_default();
    let rgb = cloud
        .colors
        .as_ref()
        .map(|c| io::pack_rgb(c.get(i).copied().unwrap_or_default()));
    let normal = cloud
        .normals
        .as_ref()
        .map(|n| n.get(i).copied().unwrap_or_default());
    let intensity = cloud
        .intensity
        .as_ref()
        .map(|v| v.get(i).copied().unwrap_or_default());
    let class = cloud
        .classification
        .as_ref()
        .map(|v| v.get(i).copied().unwrap_or_default());
    match encoding {
        PcdEncoding::Ascii => {
            for (k, v) in p.into_iter().enumerate() {
                if k > 0 {
                    buf.push(b' ');
                }
                io::push_coord(buf, v, precision);
            }
            if let Some(v) = rgb {
                buf.push(b' ');
                io::push_display(buf, v);
            }
            for v in normal.into_iter().flatten().chain(intensity) {
                buf.push(b' ');
                io::push_f32(buf, v);
            }
            if let Some(v) = class {
                buf.push(b' ');
                io::push_display(buf, v);
            }
            buf.push(b'\n');
        }
        PcdEncoding::Binary => {
            for v in p {
                match precision {
                    Precision::F32 => buf.extend_from_slice(&(v as f32).to_le_bytes()),
                    Precision::F64 => buf.extend_from_slice(&v.to_le_bytes()),
                }
            }
            if let Some(v) = rgb {
                buf.extend_from_slice(&v.to_le_bytes());
            }
            for v in normal.into_iter().flatten().chain(intensity) {
                buf.extend_from_slice(&v.to_le_bytes());
            }
            if let Some(v) = class {
                buf.push(v);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::io::testutil::*;
    use super::*;
    use proptest::prelude::*;
    use skyloc_core::testing::shared_data;

    fn to_bytes(cloud: &PointCloud, e: PcdEncoding, p: Precision) -> Vec<u8> {
        let mut out = Vec::new();
        write(&mut out, cloud, e, p).unwrap();
        out
    }

    /// Simple LZF compressor for tests (literals and back references), to
    /// build binary_compressed files.
    fn lzf_compress(input: &[u8]) -> Vec<u8> {
        const MAX_DIST: usize = 8192;
        const MAX_LEN: usize = 264;
        let mut out = Vec::new();
        let mut lit: Vec<u8> = Vec::new();
        let flush = |lit: &mut Vec<u8>, out: &mut Vec<u8>| {
            for chunk in lit.chunks(32) {
                out.push((chunk.len() - 1) as u8);
                out.extend_from_slice(chunk);
            }
            lit.clear();
        };
        let mut table: std::collections::HashMap<[u8; 3], usize> = Default::default();
        let mut i = 0;
        while i < input.len() {
            let mut best = (0, 0);
            if i + 3 <= input.len() {
                let key = [input[i], input[i + 1], input[i + 2]];
                if let Some(&j) = table.get(&key)
                    && i - j <= MAX_DIST
                {
                    let mut l = 0;
                    while i + l < input.len() && input[j + l] == input[i + l] && l < MAX_LEN {
                        l += 1;
                    }
                    best = (i - j, l);
                }
                table.insert(key, i);
            }
            if best.1 >= 3 {
                flush(&mut lit, &mut out);
                let (dist, len) = (best.0 - 1, best.1 - 2);
                if len < 7 {
                    out.push(((len as u8) << 5) | (dist >> 8) as u8);
                } else {
                    out.push((7 << 5) | (dist >> 8) as u8);
                    out.push((len - 7) as u8);
                }
                out.push((dist & 0xff) as u8);
                i += best.1;
            } else {
                lit.push(input[i]);
                i += 1;
            }
        }
        flush(&mut lit, &mut out);
        out
    }

    /// The binary_compressed encoding of a binary PCD written by [`write`].
    fn compress(binary: &[u8]) -> Vec<u8> {
        let header = parse_header(binary).unwrap();
        let n = header.points as usize;
        let data = &binary[header.data_start..];
        let sizes: Vec<usize> = header.fields.iter().map(|f| f.size * f.count).collect();
        let stride: usize = sizes.iter().sum();
        let mut columns = Vec::new();
        let mut off = 0;
        for s in &sizes {
            for i in 0..n {
                columns.extend_from_slice(&data[i * stride + off..i * stride + off + s]);
            }
            off += s;
        }
        let packed = lzf_compress(&columns);
        let head = String::from_utf8(binary[..header.data_start].to_vec()).unwrap();
        let mut out = head
            .replace("DATA binary", "DATA binary_compressed")
            .into_bytes();
        out.extend_from_slice(&(packed.len() as u32).to_le_bytes());
        out.extend_from_slice(&(columns.len() as u32).to_le_bytes());
        out.extend_from_slice(&packed);
        out
    }

    #[test]
    fn lzf_round_trip_and_errors() {
        let data: Vec<u8> = (0..5000u32)
            .flat_map(|i| ((i / 7) as u16).to_le_bytes())
            .collect();
        let packed = lzf_compress(&data);
        assert!(packed.len() < data.len() / 2);
        assert_eq!(lzf_decompress(&packed, data.len()).unwrap(), data);
        // Overlapping copy: "a" then back reference distance 1 length 9.
        assert_eq!(
            lzf_decompress(&[0, b'a', 7 << 5, 0, 0], 10).unwrap(),
            vec![b'a'; 10]
        );
        assert!(lzf_decompress(&[0, b'a', 7 << 5, 0, 1], 10).is_err());
        assert!(lzf_decompress(&[5, 1, 2], 6).is_err());
        assert!(lzf_decompress(&packed, data.len() - 1).is_err());
        assert!(lzf_decompress(&packed, data.len() + 1).is_err());
    }

    #[test]
    fn real_bunnies() {
        let Some(p0) = shared_data("pcl/bun0.pcd") else {
            return;
        };
        let Some(p4) = shared_data("pcl/bun4.pcd") else {
            return;
        };
        let b0 = super::super::read(&p0).unwrap();
        assert_eq!(b0.len(), 397);
        let normals = b0.normals.as_ref().unwrap();
        assert_eq!(
            b0.positions[0],
            ["0.0054215998", "0.11349", "0.040748999"]
                .map(|s| f64::from(s.parse::<f32>().unwrap()))
        );
        assert_eq!(normals[0], [-0.16884723, -0.45159745, -0.87609947]);
        assert!(
            normals
                .iter()
                .all(|n| ((n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt() - 1.0).abs() < 1e-3)
        );
        let b4 = super::super::read(&p4).unwrap();
        assert_eq!(b4.len(), 361);
        // bun4.pcd is v0.5 with x y z only.
        assert!(b4.normals.is_none() && b4.colors.is_none());
        assert_eq!(
            b4.positions[0],
            [
                f64::from(0.053026f32),
                0.11349f32.into(),
                0.077131f32.into()
            ]
        );
        // The two scans overlap (same bunny, about 15 cm tall).
        let (a, b) = (b0.bounds().unwrap(), b4.bounds().unwrap());
        for k in 0..3 {
            assert!(a.size()[k] > 0.05 && a.size()[k] < 0.25, "{a:?}");
            assert!(a.min[k] < b.max[k] && b.min[k] < a.max[k]);
        }
    }

    #[test]
    fn real_binary_compressed_milk() {
        let Some(p) = shared_data("pcl/milk_color.pcd") else {
            return;
        };
        let c = super::super::read(&p).unwrap();
        assert_eq!(c.len(), 13_704);
        let bounds = c.bounds().unwrap();
        assert!(c.positions.iter().flatten().all(|v| v.is_finite()));
        let size = bounds.size();
        assert!(size.iter().all(|&s| s > 0.01 && s < 2.0), "{bounds:?}");
        let colors = c.colors.as_ref().unwrap();
        assert!(colors.iter().flatten().all(|v| v % 257 == 0));
        let first = colors[0];
        assert!(colors.iter().any(|c| *c != first), "colour is constant");
        let distinct: std::collections::BTreeSet<[u16; 3]> = colors.iter().copied().collect();
        assert!(distinct.len() > 100, "{} distinct colours", distinct.len());
        // Round trip through our binary writer keeps everything.
        let back = read_bytes(&to_bytes(&c, PcdEncoding::Binary, Precision::F32)).unwrap();
        assert_eq!(back, c);
        let back = read_bytes(&compress(&to_bytes(
            &c,
            PcdEncoding::Binary,
            Precision::F32,
        )))
        .unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn header_variants_and_errors() {
        let body = "FIELDS x y z _ rgb label fpfh\nSIZE 4 4 4 1 4 4 4\nTYPE F F F U F U F\nCOUNT 1 1 1 2 1 1 3\n";
        let red = f32::from_bits(0x00ff_0000);
        let text = format!(
            "# comment\nVERSION .5\n{body}WIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA ascii\n\
1 2 3 0 0 4278255360 7 0 0 0\n\n4.5 nan 6 0 0 {red:e} 7 1 1 1\n"
        );
        let c = read_bytes(text.as_bytes()).unwrap();
        assert_eq!(c.positions[0], [1.0, 2.0, 3.0]);
        assert!(c.positions[1][1].is_nan());
        // 0xff00ff00 = a 255, r 0, g 255, b 0; `red` has the bits 0x00ff_0000.
        assert_eq!(c.colors.unwrap(), vec![[0, 65535, 0], [65535, 0, 0]]);
        let e = read_bytes(text.replace("7 1 1 1", "7 1 1").as_bytes()).unwrap_err();
        assert_eq!(e.to_string(), "line 13: expected 10 values, found 9");
        let e = read_bytes(text.replace("POINTS 2", "POINTS 3").as_bytes()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "line 9: POINTS 3 does not match WIDTH * HEIGHT = 2"
        );
        let e = read_bytes(
            text.replace("WIDTH 2\nHEIGHT 1", "WIDTH 3\nHEIGHT 1")
                .replace("POINTS 2", "POINTS 3")
                .as_bytes(),
        )
        .unwrap_err();
        assert_eq!(e.to_string(), "line 14: data ends after 2 of 3 points");
        let e = read_bytes(text.replace("TYPE F F F U", "TYPE F F F Q").as_bytes()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "line 5: field `_`: unsupported TYPE Q with SIZE 1"
        );
        let e = read_bytes(text.replace("SIZE 4 4 4 1", "SIZE 4 4 1").as_bytes()).unwrap_err();
        assert_eq!(e.to_string(), "line 4: SIZE has 6 entries for 7 fields");
        let e = read_bytes(text.replace("4.5", "4,5").as_bytes()).unwrap_err();
        assert_eq!(e.to_string(), "line 13: invalid number `4,5` for field `x`");
        let e = read_bytes(b"VERSION 0.7\nFIELDS x y\nSIZE 4 4\nTYPE F F\nWIDTH 0\nDATA ascii\n")
            .unwrap_err();
        assert_eq!(e.to_string(), "file: PCD file has no `z` field");
        // Binary truncated, at a byte offset.
        let bin = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 100\nPOINTS 100\nDATA binary\n";
        let mut data = bin.as_bytes().to_vec();
        data.extend_from_slice(&[0; 1000]);
        let e = read_bytes(&data).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "byte {}: point data truncated: need 1200 bytes, have 1000",
                bin.len()
            )
        );
    }

    #[test]
    fn binary_skips_padding_and_counts() {
        let head = "VERSION 0.7\nFIELDS x _ y z fpfh intensity rgba\nSIZE 4 1 8 4 4 2 4\nTYPE F U F F F U U\n\
COUNT 1 3 1 1 2 1 1\nWIDTH 1\nHEIGHT 2\nPOINTS 2\nDATA binary\n";
        let mut data = head.as_bytes().to_vec();
        for i in 0..2u8 {
            data.extend_from_slice(&1.5f32.to_le_bytes());
            data.extend_from_slice(&[9, 9, 9]);
            data.extend_from_slice(&(-2.25f64).to_le_bytes());
            data.extend_from_slice(&f32::NAN.to_le_bytes());
            data.extend_from_slice(&[0; 8]);
            data.extend_from_slice(&(1000u16 + u16::from(i)).to_le_bytes());
            data.extend_from_slice(&[10, 20, 30, 255]);
        }
        let c = read_bytes(&data).unwrap();
        assert_eq!(c.positions[1][..2], [1.5, -2.25]);
        assert!(c.positions[1][2].is_nan());
        assert!(c.bounds().is_none());
        assert_eq!(c.intensity.unwrap(), vec![1000.0, 1001.0]);
        assert_eq!(c.colors.unwrap(), vec![[30 * 257, 20 * 257, 10 * 257]; 2]);
    }

    #[test]
    fn big_binary_is_exact() {
        let n = 200_000;
        let cloud = PointCloud {
            positions: (0..n).map(|i| [i as f64, 0.5, -(i as f64)]).collect(),
            intensity: Some((0..n).map(|i| i as f32).collect()),
            ..PointCloud::default()
        };
        for e in [PcdEncoding::Ascii, PcdEncoding::Binary] {
            assert_eq!(
                read_bytes(&to_bytes(&cloud, e, Precision::F64)).unwrap(),
                cloud
            );
        }
    }

    proptest! {
        #![proptest_config(config(256))]
        #[test]
        fn round_trips(cloud in cloud(40)) {
            let want = colors_8bit(cloud.clone());
            for e in [PcdEncoding::Ascii, PcdEncoding::Binary] {
                let bytes = to_bytes(&cloud, e, Precision::F64);
                prop_assert_eq!(&read_bytes(&bytes).unwrap(), &want, "{:?}", e);
                if e == PcdEncoding::Binary {
                    prop_assert_eq!(&read_bytes(&compress(&bytes)).unwrap(), &want);
                }
                let back = read_bytes(&to_bytes(&cloud, e, Precision::F32)).unwrap();
                prop_assert_eq!(positions_f32(&back), positions_f32(&cloud));
                let mut rest = back.clone();
                rest.positions = want.positions.clone();
                prop_assert_eq!(&rest, &want, "{:?} f32 attributes", e);
            }
        }
    }

    proptest! {
        #![proptest_config(fuzz_config())]
        #[test]
        fn fuzz_pcd_no_panic(
            cloud in cloud(12),
            enc in 0usize..3,
            f32pos in any::<bool>(),
            muts in prop::collection::vec(mutation(), 1..6),
            random in prop::collection::vec(any::<u8>(), 0..256),
        ) {
            let precision = if f32pos { Precision::F32 } else { Precision::F64 };
            let bytes = match enc {
                0 => to_bytes(&cloud, PcdEncoding::Ascii, precision),
                1 => to_bytes(&cloud, PcdEncoding::Binary, precision),
                _ => compress(&to_bytes(&cloud, PcdEncoding::Binary, precision)),
            };
            let hl = header_end(&bytes, b"DATA ");
            let hl = hl + bytes[hl..].iter().position(|&b| b == b'\n').unwrap_or(0);
            let mutated = mutate(bytes, hl, &muts);
            let _ = read_bytes(&mutated);
            let _ = read_bytes(&random);
            let _ = lzf_decompress(&random, random.len() * 3);
            let mut prefixed = b"VERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nWIDTH 3\nPOINTS 3\nDATA binary_compressed\n".to_vec();
            prefixed.extend_from_slice(&random);
            let _ = read_bytes(&prefixed);
        }
    }
}

//! Stanford PLY: ascii, binary little endian and binary big endian.
//!
//! Reading accepts any elements (non-vertex elements such as `face` lists
//! are skipped, in binary too), vertex properties in any order and of any
//! scalar type (`char uchar short ushort int uint float double` and the
//! `int8 ... float64` aliases). Recognised vertex properties
//! (case-insensitive):
//!
//! | attribute | names | conversion |
//! |---|---|---|
//! | position | `x y z` | `float` widened to `f64` |
//! | colour | `red green blue`, `r g b`, `diffuse_red ...` | 8-bit x 257, 16-bit kept, 32-bit integers as 8-bit, floats as 0..=1 |
//! | normal | `nx ny nz`, `normal_x ...` | to `f32` |
//! | intensity | `intensity`, `scalar_intensity` | to `f32` |
//! | classification | `classification`, `scalar_classification` | rounded, clamped to 0..=255 |
//!
//! A header comment `comment crs EPSG:<code>` sets [`PointCloud::crs`]
//! (and is written when the cloud has an EPSG code). ASCII data is read one
//! element per line (blank lines are skipped); values typed `float` are
//! parsed as `f32`, as the header declares.
//!
//! Writing stores only the attributes present; positions as `float` or
//! `double` ([`Precision`]), colours as `uchar` (16-bit colour precision is
//! lost: `c8 = PointCloud::color16_to_8(c16)`), normals and intensity as
//! `float`, classification as `uchar`.

use super::PointCloud;
use super::io::{
    self, ALL_ROLES, ColorSource, Columns, Field, Has, Kind, Layout, ROLES, Record, Role, Tokens,
    is_blank, set_role, show,
};
use crate::{Location, ParseError};
use skyloc_core::crs::Crs;
use std::io::Write;

/// How a PLY file encodes its data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PlyEncoding {
    /// Text.
    Ascii,
    /// Binary, little-endian (the default: compact, fast, what most tools
    /// write).
    #[default]
    BinaryLittleEndian,
    /// Binary, big-endian.
    BinaryBigEndian,
}

impl PlyEncoding {
    fn keyword(self) -> &'static str {
        match self {
            Self::Ascii => "ascii",
            Self::BinaryLittleEndian => "binary_little_endian",
            Self::BinaryBigEndian => "binary_big_endian",
        }
    }
}

pub use super::io::Precision;

/// The type of a property.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum PropType {
    Scalar(Kind),
    List { count: Kind, item: Kind },
}

#[derive(Debug, Clone, PartialEq, Eq)]
struct Property {
    name: String,
    ty: PropType,
}

#[derive(Debug, Clone, PartialEq, Eq)]
struct Element {
    name: String,
    count: u64,
    props: Vec<Property>,
}

impl Element {
    fn has_lists(&self) -> bool {
        self.props
            .iter()
            .any(|p| matches!(p.ty, PropType::List { .. }))
    }

    /// Bytes per instance when the element has no lists.
    fn stride(&self) -> usize {
        self.props
            .iter()
            .map(|p| match p.ty {
                PropType::Scalar(k) => k.size(),
                PropType::List { .. } => 0,
            })
            .sum()
    }
}

#[derive(Debug, Clone, PartialEq)]
struct Header {
    encoding: PlyEncoding,
    elements: Vec<Element>,
    /// Byte offset of the data.
    data_start: usize,
    /// Line number of the first data line.
    data_line: u64,
    crs: Option<Crs>,
}

fn kind_of(name: &str) -> Option<Kind> {
    Some(match name {
        "char" | "int8" => Kind::I8,
        "uchar" | "uint8" => Kind::U8,
        "short" | "int16" => Kind::I16,
        "ushort" | "uint16" => Kind::U16,
        "int" | "int32" => Kind::I32,
        "uint" | "uint32" => Kind::U32,
        "float" | "float32" => Kind::F32,
        "double" | "float64" => Kind::F64,
        _ => return None,
    })
}

/// The role a column name gives.
fn role_of(name: &str) -> Option<Role> {
    Some(match name.to_ascii_lowercase().as_str() {
        "x" => Role::X,
        "y" => Role::Y,
        "z" => Role::Z,
        "red" | "r" | "diffuse_red" => Role::R,
        "green" | "g" | "diffuse_green" => Role::G,
        "blue" | "b" | "diffuse_blue" => Role::B,
        "nx" | "normal_x" => Role::Nx,
        "ny" | "normal_y" => Role::Ny,
        "nz" | "normal_z" => Role::Nz,
        "intensity" | "scalar_intensity" => Role::Intensity,
        "classification" | "scalar_classification" => Role::Class,
        _ => return None,
    })
}

/// Parse the header. Lines end in `\n` (a `\r` before it is ignored).
fn parse_header(bytes: &[u8]) -> Result<Header, ParseError> {
    let mut pos = 0usize;
    let mut line_no = 0u64;
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    let mut crs = None;
    loop {
        let rest = bytes.get(pos..).unwrap_or_default();
        if rest.is_empty() {
            return Err(ParseError::new(
                Location::Byte(pos as u64),
                "PLY header has no end_header line",
            ));
        }
        let len = rest.iter().position(|&b| b == b'\n');
        let raw = rest.get(..len.unwrap_or(rest.len())).unwrap_or_default();
        line_no += 1;
        let at = Location::Line(line_no);
        pos += raw.len() + usize::from(len.is_some());
        let line = std::str::from_utf8(raw)
            .map_err(|_| ParseError::new(at, "PLY header line is not ASCII text"))?
            .trim_end_matches('\r');
        if line_no == 1 {
            if line.trim_end() != "ply" {
                return Err(ParseError::new(
                    Location::Byte(0),
                    "not a PLY file (no `ply` magic line)",
                ));
            }
            continue;
        }
        let mut words = line.split_ascii_whitespace();
        let Some(key) = words.next() else {
            continue;
        };
        match key {
            "format" => {
                let e = match words.next() {
                    Some("ascii") => PlyEncoding::Ascii,
                    Some("binary_little_endian") => PlyEncoding::BinaryLittleEndian,
                    Some("binary_big_endian") => PlyEncoding::BinaryBigEndian,
                    other => {
                        return Err(ParseError::new(
                            at,
                            format!("unknown PLY format `{}`", other.unwrap_or("")),
                        ));
                    }
                };
                encoding = Some(e);
            }
            "comment" => {
                if words.next().is_some_and(|w| w.eq_ignore_ascii_case("crs"))
                    && let Some(code) = words.next().and_then(parse_epsg)
                {
                    crs = Some(Crs::from_epsg(code));
                }
            }
            "obj_info" => {}
            "element" => {
                let (Some(name), Some(count), None) = (words.next(), words.next(), words.next())
                else {
                    return Err(ParseError::new(at, "expected `element <name> <count>`"));
                };
                let count = count
                    .parse::<u64>()
                    .map_err(|_| ParseError::new(at, format!("invalid element count `{count}`")))?;
                elements.push(Element {
                    name: name.to_string(),
                    count,
                    props: Vec::new(),
                });
            }
            "property" => {
                let Some(el) = elements.last_mut() else {
                    return Err(ParseError::new(at, "property before any element"));
                };
                let parts: Vec<&str> = words.collect();
                let bad_type =
                    |t: &str| ParseError::new(at, format!("unknown property type `{t}`"));
                let prop = match parts.as_slice() {
                    ["list", count, item, name] => {
                        let count_kind = kind_of(count).ok_or_else(|| bad_type(count))?;
                        if count_kind.is_float() {
                            return Err(ParseError::new(
                                at,
                                format!("list count type `{count}` is not an integer type"),
                            ));
                        }
                        Property {
                            name: (*name).to_string(),
                            ty: PropType::List {
                                count: count_kind,
                                item: kind_of(item).ok_or_else(|| bad_type(item))?,
                            },
                        }
                    }
                    [ty, name] if *ty != "list" => Property {
                        name: (*name).to_string(),
                        ty: PropType::Scalar(kind_of(ty).ok_or_else(|| bad_type(ty))?),
                    },
                    _ => {
                        return Err(ParseError::new(
                            at,
                            "expected `property <type> <name>` or `property list <count type> <item type> <name>`",
                        ));
                    }
                };
                el.props.push(prop);
            }
            "end_header" => {
                let encoding =
                    encoding.ok_or_else(|| ParseError::new(at, "PLY header has no format line"))?;
                return Ok(Header {
                    encoding,
                    elements,
                    data_start: pos,
                    data_line: line_no + 1,
                    crs,
                });
            }
            other => {
                return Err(ParseError::new(
                    at,
                    format!("unknown PLY header keyword `{}`", show(other.as_bytes())),
                ));
            }
        }
    }
}

fn parse_epsg(word: &str) -> Option<u32> {
    let (auth, code) = word.split_once(':')?;
    auth.eq_ignore_ascii_case("epsg")
        .then(|| code.parse().ok())
        .flatten()
}

/// Which property (index) serves each role, after dropping incomplete
/// colour/normal triples.
fn assign_roles(vertex: &Element) -> Result<[Option<usize>; ROLES], ParseError> {
    let mut slots = [None; ROLES];
    for (i, p) in vertex.props.iter().enumerate() {
        if let Some(role) = role_of(&p.name) {
            let slot = &mut slots[role as usize];
            if slot.is_none() {
                if let PropType::List { .. } = p.ty {
                    if matches!(role, Role::X | Role::Y | Role::Z) {
                        return Err(ParseError::new(
                            Location::File,
                            format!("vertex property `{}` is a list", p.name),
                        ));
                    }
                    continue;
                }
                *slot = Some(i);
            }
        }
    }
    for (axis, role) in [("x", Role::X), ("y", Role::Y), ("z", Role::Z)] {
        if slots[role as usize].is_none() {
            return Err(ParseError::new(
                Location::File,
                format!("vertex element has no `{axis}` property"),
            ));
        }
    }
    for group in [[Role::R, Role::G, Role::B], [Role::Nx, Role::Ny, Role::Nz]] {
        if group.iter().any(|r| slots[*r as usize].is_none()) {
            for r in group {
                slots[r as usize] = None;
            }
        }
    }
    Ok(slots)
}

/// Parse a PLY file held in memory.
pub fn read_bytes(bytes: &[u8]) -> Result<PointCloud, ParseError> {
    let header = parse_header(bytes)?;
    let vi = header
        .elements
        .iter()
        .position(|e| e.name.eq_ignore_ascii_case("vertex"))
        .ok_or_else(|| ParseError::new(Location::File, "PLY file has no vertex element"))?;
    let slots = assign_roles(&header.elements[vi])?;
    let mut cloud = match header.encoding {
        PlyEncoding::Ascii => read_ascii(bytes, &header, vi, &slots)?,
        PlyEncoding::BinaryLittleEndian => read_binary(bytes, &header, vi, &slots, false)?,
        PlyEncoding::BinaryBigEndian => read_binary(bytes, &header, vi, &slots, true)?,
    };
    cloud.crs = header.crs;
    Ok(cloud)
}

fn has_of(slots: &[Option<usize>; ROLES]) -> Has {
    Has {
        colors: slots[Role::R as usize].is_some(),
        intensity: slots[Role::Intensity as usize].is_some(),
        normals: slots[Role::Nx as usize].is_some(),
        class: slots[Role::Class as usize].is_some(),
    }
}

fn truncated(at: usize, what: &str, need: u128, have: usize) -> ParseError {
    ParseError::new(
        Location::Byte(at as u64),
        format!("{what} truncated: need {need} bytes, have {have}"),
    )
}

/// Read a list count at `off`.
fn list_len(bytes: &[u8], off: usize, kind: Kind, be: bool) -> Result<u64, ParseError> {
    if off.checked_add(kind.size()).is_none_or(|e| e > bytes.len()) {
        return Err(truncated(
            off,
            "list",
            kind.size() as u128,
            bytes.len().saturating_sub(off),
        ));
    }
    let field = Field {
        base: off,
        step: 0,
        kind,
        big_endian: be,
    };
    let v = field.f64_at(bytes, 0);
    if v < 0.0 {
        return Err(ParseError::new(
            Location::Byte(off as u64),
            format!("negative list length {v}"),
        ));
    }
    Ok(v as u64)
}

/// Offset after one instance of an element with lists, starting at `off`.
fn skip_instance(
    bytes: &[u8],
    mut off: usize,
    el: &Element,
    be: bool,
) -> Result<usize, ParseError> {
    for p in &el.props {
        match p.ty {
            PropType::Scalar(k) => off = off.saturating_add(k.size()),
            PropType::List { count, item } => {
                let n = list_len(bytes, off, count, be)?;
                let body = u128::from(n) * item.size() as u128;
                let start = off + count.size();
                let have = bytes.len().saturating_sub(start);
                if body > have as u128 {
                    return Err(truncated(start, &format!("list `{}`", p.name), body, have));
                }
                off = start + body as usize;
            }
        }
    }
    if off > bytes.len() {
        return Err(truncated(
            off,
            &format!("element `{}`", el.name),
            off as u128,
            bytes.len(),
        ));
    }
    Ok(off)
}

/// Offset after all instances of `el` starting at `off`.
fn skip_element(bytes: &[u8], off: usize, el: &Element, be: bool) -> Result<usize, ParseError> {
    let have = bytes.len().saturating_sub(off);
    if !el.has_lists() {
        let need = u128::from(el.count) * el.stride() as u128;
        if need > have as u128 {
            return Err(truncated(
                off,
                &format!("element `{}` data", el.name),
                need,
                have,
            ));
        }
        return Ok(off + need as usize);
    }
    let mut off = off;
    for _ in 0..el.count {
        // Every instance holds at least one list count, so this loop ends
        // within `bytes.len()` iterations.
        off = skip_instance(bytes, off, el, be)?;
    }
    Ok(off)
}

fn read_binary(
    bytes: &[u8],
    header: &Header,
    vi: usize,
    slots: &[Option<usize>; ROLES],
    be: bool,
) -> Result<PointCloud, ParseError> {
    let mut off = header.data_start;
    for el in header.elements.iter().take(vi) {
        off = skip_element(bytes, off, el, be)?;
    }
    let vertex = &header.elements[vi];
    let have = bytes.len().saturating_sub(off);
    if vertex.has_lists() {
        return read_binary_lists(bytes, off, vertex, slots, be);
    }
    let stride = vertex.stride();
    let need = u128::from(vertex.count) * stride as u128;
    if need > have as u128 {
        return Err(truncated(off, "vertex data", need, have));
    }
    let n = vertex.count as usize;
    let mut offsets = Vec::with_capacity(vertex.props.len());
    let mut o = 0usize;
    for p in &vertex.props {
        offsets.push(o);
        if let PropType::Scalar(k) = p.ty {
            o += k.size();
        }
    }
    let field = |role: Role| -> Option<Field> {
        let i = slots[role as usize]?;
        match vertex.props.get(i)?.ty {
            PropType::Scalar(kind) => Some(Field {
                base: off + offsets.get(i)?,
                step: stride,
                kind,
                big_endian: be,
            }),
            PropType::List { .. } => None,
        }
    };
    let missing = || ParseError::new(Location::File, "vertex element has no x/y/z property");
    let layout = Layout {
        pos: [
            field(Role::X).ok_or_else(missing)?,
            field(Role::Y).ok_or_else(missing)?,
            field(Role::Z).ok_or_else(missing)?,
        ],
        color: match (field(Role::R), field(Role::G), field(Role::B)) {
            (Some(r), Some(g), Some(b)) => Some(ColorSource::Channels([r, g, b])),
            _ => None,
        },
        normal: match (field(Role::Nx), field(Role::Ny), field(Role::Nz)) {
            (Some(x), Some(y), Some(z)) => Some([x, y, z]),
            _ => None,
        },
        intensity: field(Role::Intensity),
        class: field(Role::Class),
    };
    if !layout.fits(n, bytes.len()) {
        return Err(truncated(off, "vertex data", need, have));
    }
    Ok(io::decode(bytes, n, &layout))
}

/// The role of each property (`None` when unused).
fn roles_by_prop(vertex: &Element, slots: &[Option<usize>; ROLES]) -> Vec<Option<Role>> {
    let mut roles = vec![None; vertex.props.len()];
    for role in ALL_ROLES {
        if let Some(r) = slots[role as usize].and_then(|i| roles.get_mut(i)) {
            *r = Some(role);
        }
    }
    roles
}

/// Binary vertices with list properties: walked one by one.
fn read_binary_lists(
    bytes: &[u8],
    start: usize,
    vertex: &Element,
    slots: &[Option<usize>; ROLES],
    be: bool,
) -> Result<PointCloud, ParseError> {
    let roles = roles_by_prop(vertex, slots);
    let mut cols = Columns::new(has_of(slots));
    let mut off = start;
    for _ in 0..vertex.count {
        let mut r = Record::default();
        for (p, role) in vertex.props.iter().zip(&roles) {
            match p.ty {
                PropType::Scalar(kind) => {
                    if off + kind.size() > bytes.len() {
                        return Err(truncated(
                            off,
                            "vertex data",
                            kind.size() as u128,
                            bytes.len().saturating_sub(off),
                        ));
                    }
                    if let Some(role) = role {
                        let f = Field {
                            base: off,
                            step: 0,
                            kind,
                            big_endian: be,
                        };
                        set_role(&mut r, *role, kind, f.f64_at(bytes, 0));
                    }
                    off += kind.size();
                }
                PropType::List { .. } => {
                    // Reuse the element walker on a one-property element.
                    let one = Element {
                        name: p.name.clone(),
                        count: 1,
                        props: vec![p.clone()],
                    };
                    off = skip_instance(bytes, off, &one, be)?;
                }
            }
        }
        cols.push(&r);
    }
    Ok(cols.into_cloud(None))
}

fn read_ascii(
    bytes: &[u8],
    header: &Header,
    vi: usize,
    slots: &[Option<usize>; ROLES],
) -> Result<PointCloud, ParseError> {
    let mut text = bytes.get(header.data_start..).unwrap_or_default();
    let mut line_no = header.data_line;
    // Skip the elements before the vertices: one non-blank line each.
    for el in header.elements.iter().take(vi) {
        let mut left = el.count;
        while left > 0 {
            if text.is_empty() {
                return Err(ParseError::new(
                    Location::Line(line_no),
                    format!("text ends inside element `{}`", el.name),
                ));
            }
            let end = text.iter().position(|&b| b == b'\n');
            let line = text.get(..end.unwrap_or(text.len())).unwrap_or_default();
            if !is_blank(line) {
                left -= 1;
            }
            text = text
                .get(end.map_or(text.len(), |e| e + 1)..)
                .unwrap_or_default();
            line_no += 1;
        }
    }
    let vertex = &header.elements[vi];
    let roles = roles_by_prop(vertex, slots);
    let has_lists = vertex.has_lists();
    let n_props = vertex.props.len();
    let max = usize::try_from(vertex.count).unwrap_or(usize::MAX);
    let parse = |line: &[u8], no: u64, cols: &mut Columns| -> Result<(), ParseError> {
        if is_blank(line) {
            return Ok(());
        }
        let mut toks = Tokens::new(line);
        let mut r = Record::default();
        let short = |p: &Property| {
            let found = Tokens::new(line).count();
            if has_lists {
                ParseError::new(
                    Location::Line(no),
                    format!("too few values ({found}) for property `{}`", p.name),
                )
            } else {
                io::count_error(no, n_props, found)
            }
        };
        for (p, role) in vertex.props.iter().zip(&roles) {
            match p.ty {
                PropType::Scalar(kind) => {
                    let Some(role) = *role else {
                        toks.next().ok_or_else(|| short(p))?;
                        continue;
                    };
                    let v = if kind == Kind::F32 {
                        toks.next_f32().map(|v| v.map(f64::from))
                    } else {
                        toks.next_f64()
                    };
                    let v = v.ok_or_else(|| short(p))?.map_err(|tok| {
                        ParseError::new(
                            Location::Line(no),
                            format!("invalid number `{}` for property `{}`", show(tok), p.name),
                        )
                    })?;
                    set_role(&mut r, role, kind, v);
                }
                PropType::List { .. } => {
                    let tok = toks.next().ok_or_else(|| short(p))?;
                    let k = std::str::from_utf8(tok)
                        .ok()
                        .and_then(|s| s.parse::<u64>().ok())
                        .ok_or_else(|| {
                            ParseError::new(
                                Location::Line(no),
                                format!("invalid list length `{}` for `{}`", show(tok), p.name),
                            )
                        })?;
                    for _ in 0..k {
                        toks.next().ok_or_else(|| short(p))?;
                    }
                }
            }
        }
        if toks.next().is_some() {
            let found = Tokens::new(line).count();
            return Err(if has_lists {
                ParseError::new(Location::Line(no), format!("too many values ({found})"))
            } else {
                io::count_error(no, n_props, found)
            });
        }
        cols.push(&r);
        Ok(())
    };
    let cols = io::parse_lines(text, line_no, has_of(slots), max, parse)?;
    if (cols.len() as u64) < vertex.count {
        return Err(ParseError::new(
            Location::Line(line_no + io::count_newlines(text)),
            format!(
                "vertex data ends after {} of {} vertices",
                cols.len(),
                vertex.count
            ),
        ));
    }
    Ok(cols.into_cloud(None))
}

/// Write `cloud` as PLY.
///
/// Only present attributes are written; see the module documentation for
/// the property types. A cloud whose attributes do not have one entry per
/// point is an `InvalidInput` error.
pub fn write<W: Write + ?Sized>(
    w: &mut W,
    cloud: &PointCloud,
    encoding: PlyEncoding,
    precision: Precision,
) -> std::io::Result<()> {
    io::check_cloud(cloud)?;
    let mut head = String::new();
    head.push_str("ply\n");
    head.push_str(&format!("format {} 1.0\n", encoding.keyword()));
    head.push_str("comment written by skyloc\n");
    if let Some(code) = cloud.crs.as_ref().and_then(|c| c.epsg) {
        head.push_str(&format!("comment crs EPSG:{code}\n"));
    }
    head.push_str(&format!("element vertex {}\n", cloud.len()));
    let pos_type = match precision {
        Precision::F32 => "float",
        Precision::F64 => "double",
    };
    for axis in ["x", "y", "z"] {
        head.push_str(&format!("property {pos_type} {axis}\n"));
    }
    if cloud.colors.is_some() {
        head.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    if cloud.normals.is_some() {
        head.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    if cloud.intensity.is_some() {
        head.push_str("property float intensity\n");
    }
    if cloud.classification.is_some() {
        head.push_str("property uchar classification\n");
    }
    head.push_str("end_header\n");
    w.write_all(head.as_bytes())?;
    let be = encoding == PlyEncoding::BinaryBigEndian;
    let encode = |range: std::ops::Range<usize>, buf: &mut Vec<u8>| {
        for i in range {
            encode_vertex(cloud, i, encoding, be, precision, buf);
        }
    };
    io::write_chunked(w, cloud.len(), io::POINT_CHUNK, encode)
}

macro_rules! put {
    ($buf:expr, $v:expr, $be:expr) => {
        if $be {
            $buf.extend_from_slice(&$v.to_be_bytes())
        } else {
            $buf.extend_from_slice(&$v.to_le_bytes())
        }
    };
}

#[inline]
fn encode_vertex(
    cloud: &PointCloud,
    i: usize,
    encoding: PlyEncoding,
    be: bool,
    precision: Precision,
    buf: &mut Vec<u8>,
) {
    let p = cloud.positions.get(i).copied().unwrap_or_default();
    let color = cloud.colors.as_ref().map(|c| {
        c.get(i)
            .copied()
            .unwrap_or_default()
            .map(PointCloud::color16_to_8)
    });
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
    if encoding == PlyEncoding::Ascii {
        let mut first = true;
        let mut sep = |buf: &mut Vec<u8>| {
            if !first {
                buf.push(b' ');
            }
            first = false;
        };
        for v in p {
            sep(buf);
            io::push_coord(buf, v, precision);
        }
        for c in color.into_iter().flatten() {
            sep(buf);
            io::push_display(buf, c);
        }
        for v in normal.into_iter().flatten().chain(intensity) {
            sep(buf);
            io::push_f32(buf, v);
        }
        if let Some(v) = class {
            sep(buf);
            io::push_display(buf, v);
        }
        buf.push(b'\n');
        return;
    }
    for v in p {
        match precision {
            Precision::F32 => put!(buf, v as f32, be),
            Precision::F64 => put!(buf, v, be),
        }
    }
    if let Some(c) = color {
        buf.extend_from_slice(&c);
    }
    for v in normal.into_iter().flatten() {
        put!(buf, v, be);
    }
    if let Some(v) = intensity {
        put!(buf, v, be);
    }
    if let Some(v) = class {
        buf.push(v);
    }
}

#[cfg(test)]
mod tests {
    use super::super::io::testutil::*;
    use super::*;
    use proptest::prelude::*;

    const ENCODINGS: [PlyEncoding; 3] = [
        PlyEncoding::Ascii,
        PlyEncoding::BinaryLittleEndian,
        PlyEncoding::BinaryBigEndian,
    ];

    fn to_bytes(cloud: &PointCloud, e: PlyEncoding, p: Precision) -> Vec<u8> {
        let mut out = Vec::new();
        write(&mut out, cloud, e, p).unwrap();
        out
    }

    #[test]
    fn reads_ascii_with_faces_and_any_order() {
        let text = b"ply\r\nformat ascii 1.0\r\ncomment crs EPSG:32615\r\nobj_info x\r\n\
element vertex 3\r\nproperty uchar green\r\nproperty double z\r\nproperty float x\r\nproperty float y\r\n\
property uchar red\r\nproperty uchar blue\r\nproperty float extra\r\nproperty float scalar_Intensity\r\n\
element face 1\r\nproperty list uchar int vertex_indices\r\nend_header\r\n\
10 3.25 1 2 255 0 9 7\r\n\r\n20 6.5 4 5 0 255 9 8\r\n30 9 7 8 1 2 3 9\r\n3 0 1 2\r\n";
        let c = read_bytes(text).unwrap();
        assert_eq!(
            c.positions,
            vec![[1.0, 2.0, 3.25], [4.0, 5.0, 6.5], [7.0, 8.0, 9.0]]
        );
        assert_eq!(
            c.colors.unwrap(),
            vec![[65535, 2570, 0], [0, 5140, 65535], [257, 7710, 514]]
        );
        assert_eq!(c.intensity.unwrap(), vec![7.0, 8.0, 9.0]);
        assert!(c.normals.is_none() && c.classification.is_none());
        assert_eq!(c.crs.unwrap().epsg, Some(32615));
    }

    #[test]
    fn skips_binary_faces_before_vertices() {
        // A face element (with lists) before the vertex element, big endian.
        let mut data = b"ply\nformat binary_big_endian 1.0\nelement face 2\n\
property list uchar int vertex_indices\nproperty short flags\nelement vertex 2\n\
property float x\nproperty float y\nproperty float z\nproperty ushort red\nproperty ushort green\n\
property ushort blue\nproperty list uchar float extra\nend_header\n"
            .to_vec();
        for face in [[0i32, 1, 2].as_slice(), &[1, 0]] {
            data.push(face.len() as u8);
            for v in face {
                data.extend_from_slice(&v.to_be_bytes());
            }
            data.extend_from_slice(&7i16.to_be_bytes());
        }
        for (i, p) in [[1.0f32, 2.0, 3.0], [4.0, 5.0, 6.0]].iter().enumerate() {
            for v in p {
                data.extend_from_slice(&v.to_be_bytes());
            }
            for c in [1000u16, 2000, 65535] {
                data.extend_from_slice(&c.to_be_bytes());
            }
            data.push(i as u8);
            for _ in 0..i {
                data.extend_from_slice(&1.5f32.to_be_bytes());
            }
        }
        let c = read_bytes(&data).unwrap();
        assert_eq!(c.positions, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        assert_eq!(c.colors.unwrap(), vec![[1000, 2000, 65535]; 2]);
        // Truncating the vertex data is reported at a byte offset.
        let e = read_bytes(&data[..data.len() - 3]).unwrap_err();
        assert!(matches!(e.at, Location::Byte(_)), "{e}");
    }

    #[test]
    fn float_colors_normals_class() {
        let text = b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
property float z\nproperty float r\nproperty float g\nproperty float b\nproperty float normal_x\n\
property float normal_y\nproperty float normal_z\nproperty int classification\nend_header\n\
0 0 0 1 0.5 0 0 0 1 300\n";
        let c = read_bytes(text).unwrap();
        assert_eq!(c.colors.unwrap(), vec![[65535, 32768, 0]]);
        assert_eq!(c.normals.unwrap(), vec![[0.0, 0.0, 1.0]]);
        assert_eq!(c.classification.unwrap(), vec![255]);
    }

    #[test]
    fn error_messages() {
        let head = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n";
        let e = read_bytes(format!("{head}1 2 3 4 5 6\n1 2 3 4\n").as_bytes()).unwrap_err();
        assert_eq!(e.to_string(), "line 12: expected 6 values, found 4");
        let e = read_bytes(format!("{head}1 2 3 4 5 6\n1 2 q 4 5 6\n").as_bytes()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "line 12: invalid number `q` for property `z`"
        );
        let e = read_bytes(format!("{head}1 2 3 4 5 6\n").as_bytes()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "line 12: vertex data ends after 1 of 3 vertices"
        );
        let bin = "ply\nformat binary_little_endian 1.0\nelement vertex 400\nproperty float x\n\
property float y\nproperty float z\nend_header\n";
        let mut data = bin.as_bytes().to_vec();
        data.extend_from_slice(&[0u8; 1200]);
        let e = read_bytes(&data).unwrap_err();
        assert_eq!(
            e.to_string(),
            format!(
                "byte {}: vertex data truncated: need 4800 bytes, have 1200",
                bin.len()
            )
        );
        let e =
            read_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n")
                .unwrap_err();
        assert_eq!(e.to_string(), "file: vertex element has no `y` property");
        let e = read_bytes(b"ply\nformat ascii 1.0\nproperty float x\n").unwrap_err();
        assert_eq!(e.to_string(), "line 3: property before any element");
        let e =
            read_bytes(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty flot x\n").unwrap_err();
        assert_eq!(e.to_string(), "line 4: unknown property type `flot`");
        assert!(read_bytes(b"PLY\n").is_err());
        assert!(read_bytes(b"ply\nformat ascii 1.0\n").is_err());
    }

    #[test]
    fn big_binary_is_parallel_and_exact() {
        let n = 300_000;
        let cloud = PointCloud {
            positions: (0..n)
                .map(|i| [i as f64, -(i as f64) * 0.5, 1e6 + i as f64])
                .collect(),
            colors: Some((0..n).map(|i| [(i % 256) as u16 * 257, 0, 65535]).collect()),
            ..PointCloud::default()
        };
        for e in ENCODINGS {
            let back = read_bytes(&to_bytes(&cloud, e, Precision::F64)).unwrap();
            assert_eq!(back, cloud, "{e:?}");
        }
    }

    fn expected(cloud: &PointCloud) -> PointCloud {
        colors_8bit(cloud.clone())
    }

    proptest! {
        #![proptest_config(config(256))]
        #[test]
        fn round_trips(cloud in cloud(40), epsg in prop::option::of(1024u32..33000)) {
            let mut cloud = cloud;
            cloud.crs = epsg.map(Crs::from_epsg);
            let want = expected(&cloud);
            for e in ENCODINGS {
                let back = read_bytes(&to_bytes(&cloud, e, Precision::F64)).unwrap();
                prop_assert_eq!(&back, &want, "{:?} f64", e);
                let back = read_bytes(&to_bytes(&cloud, e, Precision::F32)).unwrap();
                prop_assert_eq!(positions_f32(&back), positions_f32(&cloud), "{:?} f32", e);
                prop_assert!(back.positions.iter().flatten().all(|v| f64::from(*v as f32) == *v));
                let mut rest = back.clone();
                rest.positions = want.positions.clone();
                prop_assert_eq!(&rest, &want, "{:?} f32 attributes", e);
            }
        }
    }

    proptest! {
        #![proptest_config(fuzz_config())]
        #[test]
        fn fuzz_ply_no_panic(
            cloud in cloud(12),
            enc in 0usize..3,
            f32pos in any::<bool>(),
            faces in any::<bool>(),
            muts in prop::collection::vec(mutation(), 1..6),
            random in prop::collection::vec(any::<u8>(), 0..256),
        ) {
            let precision = if f32pos { Precision::F32 } else { Precision::F64 };
            let mut bytes = to_bytes(&cloud, ENCODINGS[enc], precision);
            if faces {
                // Add a face element with lists after the vertices.
                let at = header_end(&bytes, b"end_header\n") - b"end_header\n".len();
                bytes.splice(at..at, b"element face 2\nproperty list uchar int v\n".iter().copied());
                if enc == 0 {
                    bytes.extend_from_slice(b"3 0 1 2\n2 1 0\n");
                } else {
                    bytes.extend_from_slice(&[1, 0, 0, 0, 0, 0]);
                }
            }
            let hl = header_end(&bytes, b"end_header\n");
            let mutated = mutate(bytes, hl, &muts);
            let _ = read_bytes(&mutated);
            let _ = read_bytes(&random);
            let mut prefixed = b"ply\nformat binary_little_endian 1.0\n".to_vec();
            prefixed.extend_from_slice(&random);
            let _ = read_bytes(&prefixed);
        }
    }
}

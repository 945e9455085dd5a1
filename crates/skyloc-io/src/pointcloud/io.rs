//! The decoding machinery the point-cloud readers share: typed binary
//! fields decoded in parallel, parallel line-oriented text parsing and fast,
//! correctly rounded number parsing, and the writers' number formatting.

use super::PointCloud;
use crate::{Location, ParseError};
use rayon::prelude::*;
use skyloc_core::crs::Crs;
use std::io::Write;
use std::ops::Range;

/// Precision of positions in written files (shared by every writer).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Precision {
    /// Single precision (`float`, `<f4`); loses precision beyond about 7
    /// significant digits (millimetres at 10 km).
    F32,
    /// Double precision (`double`, `<f8`): lossless, the default.
    #[default]
    F64,
}

// ---------------------------------------------------------------------------
// Shared machinery (crate-internal).

/// Points decoded per parallel task (fixed, so results never depend on the
/// number of threads).
pub(crate) const POINT_CHUNK: usize = 1 << 13;
/// Bytes of text parsed per parallel task (cut at the next line end).
const TEXT_CHUNK: usize = 1 << 20;
/// Chunks encoded in parallel before being written out in order.
const WRITE_BATCH: usize = 16;

/// What a column (a PLY property, a PCD field, an XYZ column) means to
/// the readers: the one column layout they share. Each format maps its own
/// names to these; `Packed` is PCD's packed `rgb` float.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Role {
    X,
    Y,
    Z,
    R,
    G,
    B,
    Nx,
    Ny,
    Nz,
    Intensity,
    Class,
    Packed,
}

/// Number of [`Role`]s (the length of a slot table indexed by role).
pub(crate) const ROLES: usize = 12;
/// Every [`Role`], in index order.
pub(crate) const ALL_ROLES: [Role; ROLES] = [
    Role::X,
    Role::Y,
    Role::Z,
    Role::R,
    Role::G,
    Role::B,
    Role::Nx,
    Role::Ny,
    Role::Nz,
    Role::Intensity,
    Role::Class,
    Role::Packed,
];

/// Store a value parsed as `f64` (of sample type `kind`) into its role's
/// slot; packed colours come as their 32-bit value.
#[inline]
pub(crate) fn set_role(r: &mut Record, role: Role, kind: Kind, v: f64) {
    match role {
        Role::X => r.pos[0] = v,
        Role::Y => r.pos[1] = v,
        Role::Z => r.pos[2] = v,
        Role::R => r.color[0] = color_from_f64(kind, v),
        Role::G => r.color[1] = color_from_f64(kind, v),
        Role::B => r.color[2] = color_from_f64(kind, v),
        Role::Nx => r.normal[0] = v as f32,
        Role::Ny => r.normal[1] = v as f32,
        Role::Nz => r.normal[2] = v as f32,
        Role::Intensity => r.intensity = v as f32,
        Role::Class => r.class = class_from_f64(v),
        Role::Packed => r.color = unpack_rgb(v as u32),
    }
}

/// A scalar type of a binary field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Kind {
    /// Signed 8-bit integer.
    I8,
    /// Unsigned 8-bit integer.
    U8,
    /// Signed 16-bit integer.
    I16,
    /// Unsigned 16-bit integer.
    U16,
    /// Signed 32-bit integer.
    I32,
    /// Unsigned 32-bit integer.
    U32,
    /// Signed 64-bit integer.
    I64,
    /// Unsigned 64-bit integer.
    U64,
    /// IEEE half precision.
    F16,
    /// IEEE single precision.
    F32,
    /// IEEE double precision.
    F64,
}

impl Kind {
    /// Size in bytes.
    pub(crate) fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 | Self::F16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::I64 | Self::U64 | Self::F64 => 8,
        }
    }

    /// True for the floating-point kinds.
    pub(crate) fn is_float(self) -> bool {
        matches!(self, Self::F16 | Self::F32 | Self::F64)
    }
}

/// Where the values of one field lie in a buffer: value `i` is the
/// `kind.size()` bytes at `base + i * step`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Field {
    /// Offset of the first value.
    pub base: usize,
    /// Distance between consecutive values.
    pub step: usize,
    /// Scalar type.
    pub kind: Kind,
    /// Big-endian byte order.
    pub big_endian: bool,
}

#[inline]
fn bytes_at<const N: usize>(data: &[u8], off: usize) -> [u8; N] {
    data.get(off..off.saturating_add(N))
        .and_then(|s| <[u8; N]>::try_from(s).ok())
        .unwrap_or([0; N])
}

macro_rules! read_num {
    ($t:ty, $data:expr, $off:expr, $be:expr) => {{
        let b = bytes_at::<{ std::mem::size_of::<$t>() }>($data, $off);
        if $be {
            <$t>::from_be_bytes(b)
        } else {
            <$t>::from_le_bytes(b)
        }
    }};
}

impl Field {
    /// True when `n` values of this field lie inside a buffer of `len` bytes.
    pub(crate) fn fits(&self, n: usize, len: usize) -> bool {
        if n == 0 {
            return true;
        }
        (n - 1)
            .checked_mul(self.step)
            .and_then(|v| v.checked_add(self.base))
            .and_then(|v| v.checked_add(self.kind.size()))
            .is_some_and(|end| end <= len)
    }

    #[inline]
    fn offset(&self, i: usize) -> usize {
        self.base.wrapping_add(i.wrapping_mul(self.step))
    }

    /// Value `i` as `f64` (0 when out of the buffer, which [`Field::fits`]
    /// rules out).
    #[inline]
    pub(crate) fn f64_at(&self, data: &[u8], i: usize) -> f64 {
        let off = self.offset(i);
        let be = self.big_endian;
        match self.kind {
            Kind::I8 => f64::from(read_num!(i8, data, off, be)),
            Kind::U8 => f64::from(read_num!(u8, data, off, be)),
            Kind::I16 => f64::from(read_num!(i16, data, off, be)),
            Kind::U16 => f64::from(read_num!(u16, data, off, be)),
            Kind::I32 => f64::from(read_num!(i32, data, off, be)),
            Kind::U32 => f64::from(read_num!(u32, data, off, be)),
            Kind::I64 => read_num!(i64, data, off, be) as f64,
            Kind::U64 => read_num!(u64, data, off, be) as f64,
            Kind::F16 => f16_to_f64(read_num!(u16, data, off, be)),
            Kind::F32 => f64::from(read_num!(f32, data, off, be)),
            Kind::F64 => read_num!(f64, data, off, be),
        }
    }

    /// The raw 32 bits of value `i` (for packed colours; 0 unless the kind
    /// has 4 bytes).
    #[inline]
    pub(crate) fn bits32_at(&self, data: &[u8], i: usize) -> u32 {
        if self.kind.size() == 4 {
            read_num!(u32, data, self.offset(i), self.big_endian)
        } else {
            0
        }
    }
}

/// An IEEE half-precision value (bits) as `f64`.
pub(crate) fn f16_to_f64(bits: u16) -> f64 {
    const EXP_MASK: u16 = 0x1f;
    const MANT_BITS: i32 = 10;
    const MANT_MASK: u16 = 0x3ff;
    const BIAS: i32 = 15;
    let sign = if bits & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = (bits >> MANT_BITS) & EXP_MASK;
    let mant = f64::from(bits & MANT_MASK);
    let scale = f64::from(1u32 << MANT_BITS);
    let v = match exp {
        0 => mant / scale * 2f64.powi(1 - BIAS),
        0x1f if mant == 0.0 => f64::INFINITY,
        0x1f => f64::NAN,
        e => (1.0 + mant / scale) * 2f64.powi(i32::from(e) - BIAS),
    };
    sign * v
}

/// A colour channel value of type `kind` on the 16-bit scale: 8-bit types
/// are scaled by 257, 16-bit types kept, 32/64-bit integers taken as 8-bit
/// values (clamped to 0..=255; writers that use `int` for colours write
/// 8-bit values), floats taken as 0..=1 (clamped). Negative values and NaN
/// become 0.
pub(crate) fn color_from_f64(kind: Kind, v: f64) -> u16 {
    const MAX8: f64 = 255.0;
    const MAX16: f64 = 65535.0;
    match kind {
        Kind::U16 | Kind::I16 => round_clamp(v, MAX16) as u16,
        Kind::F16 | Kind::F32 | Kind::F64 => round_clamp(v.clamp(0.0, 1.0) * MAX16, MAX16) as u16,
        _ => PointCloud::color8_to_16(round_clamp(v, MAX8) as u8),
    }
}

/// `v` clamped to `0..=max` and rounded half away from zero (NaN = 0);
/// `max` is a small integer. Cheaper than `f64::round` (a libm call on
/// baseline x86-64).
#[inline]
fn round_clamp(v: f64, max: f64) -> f64 {
    const HALF: f64 = 0.5;
    if v.is_nan() {
        return 0.0;
    }
    let c = v.clamp(0.0, max);
    let t = c as u32 as f64;
    if c - t >= HALF { t + 1.0 } else { t }
}

/// A classification code from any numeric value (rounded, clamped to
/// 0..=255, NaN = 0).
pub(crate) fn class_from_f64(v: f64) -> u8 {
    const MAX: f64 = 255.0;
    round_clamp(v, MAX) as u8
}

/// Where a colour comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ColorSource {
    /// Three channels (red, green, blue), converted by [`color_from_f64`].
    Channels([Field; 3]),
    /// One 32-bit value packed as bytes `b, g, r, a` in little-endian order
    /// (PCL's `rgb`/`rgba`).
    Packed(Field),
}

/// Unpack a PCL `rgb`/`rgba` value (`0xAARRGGBB`) to 16-bit channels.
#[inline]
pub(crate) fn unpack_rgb(v: u32) -> [u16; 3] {
    let [b, g, r, _a] = v.to_le_bytes();
    [
        PointCloud::color8_to_16(r),
        PointCloud::color8_to_16(g),
        PointCloud::color8_to_16(b),
    ]
}

/// Pack 16-bit channels as PCL's `rgb` (`0xAARRGGBB`, alpha 255).
#[inline]
pub(crate) fn pack_rgb(c: [u16; 3]) -> u32 {
    u32::from_le_bytes([
        PointCloud::color16_to_8(c[2]),
        PointCloud::color16_to_8(c[1]),
        PointCloud::color16_to_8(c[0]),
        u8::MAX,
    ])
}

/// The fields of a fixed-layout binary point block.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Layout {
    /// x, y, z.
    pub pos: [Field; 3],
    /// Colour.
    pub color: Option<ColorSource>,
    /// Normal x, y, z.
    pub normal: Option<[Field; 3]>,
    /// Intensity.
    pub intensity: Option<Field>,
    /// Classification.
    pub class: Option<Field>,
}

impl Layout {
    /// A layout with positions only.
    pub(crate) fn positions(pos: [Field; 3]) -> Self {
        Self {
            pos,
            color: None,
            normal: None,
            intensity: None,
            class: None,
        }
    }

    fn fields(&self) -> impl Iterator<Item = &Field> {
        let color: &[Field] = match &self.color {
            Some(ColorSource::Channels(c)) => c,
            Some(ColorSource::Packed(f)) => std::slice::from_ref(f),
            None => &[],
        };
        self.pos
            .iter()
            .chain(color)
            .chain(self.normal.iter().flatten())
            .chain(self.intensity.iter())
            .chain(self.class.iter())
    }

    /// True when `n` points of every field lie inside `len` bytes.
    pub(crate) fn fits(&self, n: usize, len: usize) -> bool {
        self.fields().all(|f| f.fits(n, len))
    }
}

struct Part<'a> {
    start: usize,
    pos: &'a mut [[f64; 3]],
    color: Option<&'a mut [[u16; 3]]>,
    normal: Option<&'a mut [[f32; 3]]>,
    intensity: Option<&'a mut [f32]>,
    class: Option<&'a mut [u8]>,
}

fn split_opt<'a, T>(rest: &mut Option<&'a mut [T]>, k: usize) -> Option<&'a mut [T]> {
    let s = rest.take()?;
    let (a, b) = s.split_at_mut_checked(k)?;
    *rest = Some(b);
    Some(a)
}

/// Call `f(j, value)` for the values `start..start + len` of `field`, with
/// the type and byte-order dispatch hoisted out of the loop.
#[inline(always)]
fn each_value<F: FnMut(usize, f64)>(
    field: &Field,
    data: &[u8],
    start: usize,
    len: usize,
    mut f: F,
) {
    macro_rules! go {
        ($t:ty, $conv:expr) => {{
            const N: usize = std::mem::size_of::<$t>();
            if field.big_endian {
                for j in 0..len {
                    let v = <$t>::from_be_bytes(bytes_at::<N>(data, field.offset(start + j)));
                    f(j, ($conv)(v));
                }
            } else {
                for j in 0..len {
                    let v = <$t>::from_le_bytes(bytes_at::<N>(data, field.offset(start + j)));
                    f(j, ($conv)(v));
                }
            }
        }};
    }
    match field.kind {
        Kind::I8 => go!(i8, f64::from),
        Kind::U8 => go!(u8, f64::from),
        Kind::I16 => go!(i16, f64::from),
        Kind::U16 => go!(u16, f64::from),
        Kind::I32 => go!(i32, f64::from),
        Kind::U32 => go!(u32, f64::from),
        Kind::I64 => go!(i64, |v: i64| v as f64),
        Kind::U64 => go!(u64, |v: u64| v as f64),
        Kind::F16 => go!(u16, f16_to_f64),
        Kind::F32 => go!(f32, f64::from),
        Kind::F64 => go!(f64, |v: f64| v),
    }
}

/// Call `f(j, [a, b, c])` for the values `start..start + len` of three
/// fields of one kind and byte order, in one pass. False (and nothing
/// called) when the fields differ in kind or byte order.
#[inline(always)]
fn each_triple<F: FnMut(usize, [f64; 3])>(
    fields: &[Field; 3],
    data: &[u8],
    start: usize,
    len: usize,
    mut f: F,
) -> bool {
    let [a, b, c] = fields;
    let (kind, be) = (a.kind, a.big_endian);
    if [b, c].iter().any(|x| x.kind != kind || x.big_endian != be) {
        return false;
    }
    macro_rules! go {
        ($t:ty, $conv:expr, $from:ident) => {{
            const N: usize = std::mem::size_of::<$t>();
            let rd = |o: usize| ($conv)(<$t>::$from(bytes_at::<N>(data, o)));
            for j in 0..len {
                let i = start + j;
                f(j, [rd(a.offset(i)), rd(b.offset(i)), rd(c.offset(i))]);
            }
        }};
    }
    macro_rules! both {
        ($t:ty, $conv:expr) => {
            if be {
                go!($t, $conv, from_be_bytes)
            } else {
                go!($t, $conv, from_le_bytes)
            }
        };
    }
    match kind {
        Kind::U8 => both!(u8, f64::from),
        Kind::U16 => both!(u16, f64::from),
        Kind::F32 => both!(f32, f64::from),
        Kind::F64 => both!(f64, |v: f64| v),
        _ => return false,
    }
    true
}

/// Fill `out` from three fields.
fn fill_f64x3(out: &mut [[f64; 3]], fields: &[Field; 3], data: &[u8], start: usize) {
    let done = each_triple(fields, data, start, out.len(), |j, v| {
        if let Some(o) = out.get_mut(j) {
            *o = v;
        }
    });
    if !done {
        for (k, field) in fields.iter().enumerate() {
            each_value(field, data, start, out.len(), |j, v| {
                if let Some(o) = out.get_mut(j).and_then(|p| p.get_mut(k)) {
                    *o = v;
                }
            });
        }
    }
}

/// Fill `out` from three fields.
fn fill_f32x3(out: &mut [[f32; 3]], fields: &[Field; 3], data: &[u8], start: usize) {
    let done = each_triple(fields, data, start, out.len(), |j, v| {
        if let Some(o) = out.get_mut(j) {
            *o = v.map(|x| x as f32);
        }
    });
    if !done {
        for (k, field) in fields.iter().enumerate() {
            each_value(field, data, start, out.len(), |j, v| {
                if let Some(o) = out.get_mut(j).and_then(|p| p.get_mut(k)) {
                    *o = v as f32;
                }
            });
        }
    }
}

/// Fill `out` from three colour channels (see [`color_from_f64`]).
fn fill_color(out: &mut [[u16; 3]], fields: &[Field; 3], data: &[u8], start: usize) {
    let len = out.len();
    let kind = fields[0].kind;
    let done = match kind {
        // Exact integers: plain casts.
        Kind::U8 => each_triple(fields, data, start, len, |j, v| {
            if let Some(o) = out.get_mut(j) {
                *o = v.map(|x| x as u16 * super::COLOR8_TO_16);
            }
        }),
        Kind::U16 => each_triple(fields, data, start, len, |j, v| {
            if let Some(o) = out.get_mut(j) {
                *o = v.map(|x| x as u16);
            }
        }),
        _ => false,
    };
    if !done {
        for (k, field) in fields.iter().enumerate() {
            let kind = field.kind;
            each_value(field, data, start, len, |j, v| {
                if let Some(o) = out.get_mut(j).and_then(|p| p.get_mut(k)) {
                    *o = color_from_f64(kind, v);
                }
            });
        }
    }
}

impl Part<'_> {
    fn fill(self, data: &[u8], layout: &Layout) {
        let start = self.start;
        fill_f64x3(self.pos, &layout.pos, data, start);
        match (self.color, layout.color) {
            (Some(out), Some(ColorSource::Channels(fields))) => {
                fill_color(out, &fields, data, start);
            }
            (Some(out), Some(ColorSource::Packed(f))) => {
                for (j, c) in out.iter_mut().enumerate() {
                    *c = unpack_rgb(f.bits32_at(data, start + j));
                }
            }
            _ => {}
        }
        if let (Some(out), Some(fields)) = (self.normal, layout.normal) {
            fill_f32x3(out, &fields, data, start);
        }
        if let (Some(out), Some(f)) = (self.intensity, layout.intensity) {
            each_value(&f, data, start, out.len(), |j, v| {
                if let Some(o) = out.get_mut(j) {
                    *o = v as f32;
                }
            });
        }
        if let (Some(out), Some(f)) = (self.class, layout.class) {
            each_value(&f, data, start, out.len(), |j, v| {
                if let Some(o) = out.get_mut(j) {
                    *o = class_from_f64(v);
                }
            });
        }
    }
}

/// Decode `n` points laid out as `layout` says, in parallel over fixed
/// chunks. The caller checks `layout.fits(n, data.len())` first (values
/// outside the buffer would read as 0).
pub(crate) fn decode(data: &[u8], n: usize, layout: &Layout) -> PointCloud {
    let mut positions = vec![[0.0f64; 3]; n];
    let mut colors = layout.color.map(|_| vec![[0u16; 3]; n]);
    let mut normals = layout.normal.map(|_| vec![[0f32; 3]; n]);
    let mut intensity = layout.intensity.map(|_| vec![0f32; n]);
    let mut classification = layout.class.map(|_| vec![0u8; n]);
    {
        let mut parts = Vec::with_capacity(n.div_ceil(POINT_CHUNK));
        let mut pos_rest: &mut [[f64; 3]] = &mut positions;
        let mut color_rest = colors.as_deref_mut();
        let mut normal_rest = normals.as_deref_mut();
        let mut intensity_rest = intensity.as_deref_mut();
        let mut class_rest = classification.as_deref_mut();
        let mut start = 0;
        while !pos_rest.is_empty() {
            let k = POINT_CHUNK.min(pos_rest.len());
            let (pos, rest) = std::mem::take(&mut pos_rest).split_at_mut(k);
            pos_rest = rest;
            parts.push(Part {
                start,
                pos,
                color: split_opt(&mut color_rest, k),
                normal: split_opt(&mut normal_rest, k),
                intensity: split_opt(&mut intensity_rest, k),
                class: split_opt(&mut class_rest, k),
            });
            start += k;
        }
        parts.into_par_iter().for_each(|p| p.fill(data, layout));
    }
    PointCloud {
        positions,
        colors,
        intensity,
        normals,
        classification,
        crs: None,
    }
}

/// Which optional attributes a text reader produces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct Has {
    /// Colours.
    pub colors: bool,
    /// Intensity.
    pub intensity: bool,
    /// Normals.
    pub normals: bool,
    /// Classification.
    pub class: bool,
}

/// One point parsed from text.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct Record {
    /// Position.
    pub pos: [f64; 3],
    /// Colour (16-bit scale).
    pub color: [u16; 3],
    /// Normal.
    pub normal: [f32; 3],
    /// Intensity.
    pub intensity: f32,
    /// Classification.
    pub class: u8,
}

/// Columns of points accumulated by text readers.
#[derive(Debug, Clone, Default)]
pub(crate) struct Columns {
    has: Has,
    positions: Vec<[f64; 3]>,
    colors: Vec<[u16; 3]>,
    normals: Vec<[f32; 3]>,
    intensity: Vec<f32>,
    class: Vec<u8>,
}

impl Columns {
    /// Empty columns for the attributes in `has`.
    pub(crate) fn new(has: Has) -> Self {
        Self {
            has,
            ..Self::default()
        }
    }

    /// Number of points.
    pub(crate) fn len(&self) -> usize {
        self.positions.len()
    }

    /// Append one point (only the attributes in `has` are kept).
    #[inline]
    pub(crate) fn push(&mut self, r: &Record) {
        self.positions.push(r.pos);
        if self.has.colors {
            self.colors.push(r.color);
        }
        if self.has.normals {
            self.normals.push(r.normal);
        }
        if self.has.intensity {
            self.intensity.push(r.intensity);
        }
        if self.has.class {
            self.class.push(r.class);
        }
    }

    fn append(&mut self, mut other: Self) {
        self.positions.append(&mut other.positions);
        self.colors.append(&mut other.colors);
        self.normals.append(&mut other.normals);
        self.intensity.append(&mut other.intensity);
        self.class.append(&mut other.class);
    }

    fn truncate(&mut self, n: usize) {
        self.positions.truncate(n);
        self.colors.truncate(n);
        self.normals.truncate(n);
        self.intensity.truncate(n);
        self.class.truncate(n);
    }

    /// The point cloud (with `crs`).
    pub(crate) fn into_cloud(self, crs: Option<Crs>) -> PointCloud {
        let has = self.has;
        PointCloud {
            positions: self.positions,
            colors: has.colors.then_some(self.colors),
            intensity: has.intensity.then_some(self.intensity),
            normals: has.normals.then_some(self.normals),
            classification: has.class.then_some(self.class),
            crs,
        }
    }
}

/// Number of `\n` in `bytes` (vectorised by the compiler).
pub(crate) fn count_newlines(bytes: &[u8]) -> u64 {
    bytes.iter().filter(|&&b| b == b'\n').count() as u64
}

/// Parse the lines of `text` in parallel over fixed chunks of text.
///
/// `parse(line, line_number, columns)` handles one line (without its `\n`;
/// it may end in `\r`) and pushes at most one point, only when the whole
/// line parsed. `first_line` is the 1-based number of the first line.
/// Parsing stops once `max_records` points were found: errors on later
/// lines are ignored (for PLY elements after the vertices, or trailing
/// garbage). The caller checks the number of points found.
pub(crate) fn parse_lines<F>(
    text: &[u8],
    first_line: u64,
    has: Has,
    max_records: usize,
    parse: F,
) -> std::result::Result<Columns, ParseError>
where
    F: Fn(&[u8], u64, &mut Columns) -> std::result::Result<(), ParseError> + Sync,
{
    let mut chunks = Vec::new();
    let mut rest = text;
    while !rest.is_empty() {
        let cut = rest
            .get(TEXT_CHUNK..)
            .and_then(|tail| tail.iter().position(|&b| b == b'\n'))
            .map_or(rest.len(), |p| TEXT_CHUNK + p + 1);
        let (chunk, tail) = rest.split_at(cut.min(rest.len()));
        chunks.push(chunk);
        rest = tail;
    }
    let newlines: Vec<u64> = chunks.par_iter().map(|c| count_newlines(c)).collect();
    let mut firsts = Vec::with_capacity(chunks.len());
    let mut line = first_line;
    for nl in &newlines {
        firsts.push(line);
        line += nl;
    }
    let results: Vec<(Columns, Option<ParseError>)> = chunks
        .par_iter()
        .zip(firsts.par_iter())
        .map(|(chunk, &first)| {
            let mut cols = Columns::new(has);
            for (line_no, line) in (first..).zip(Lines(chunk)) {
                if cols.len() >= max_records {
                    break;
                }
                if let Err(e) = parse(line, line_no, &mut cols) {
                    return (cols, Some(e));
                }
            }
            (cols, None)
        })
        .collect();
    let mut out = Columns::new(has);
    for (cols, err) in results {
        out.append(cols);
        if out.len() >= max_records {
            out.truncate(max_records);
            return Ok(out);
        }
        if let Some(e) = err {
            return Err(e);
        }
    }
    Ok(out)
}

/// Position of the first `needle` in `s` (eight bytes at a time).
#[inline]
pub(crate) fn find_byte(s: &[u8], needle: u8) -> Option<usize> {
    const LO: u64 = 0x0101_0101_0101_0101;
    const HI: u64 = 0x8080_8080_8080_8080;
    const WORD: usize = 8;
    let pattern = LO * u64::from(needle);
    let mut words = s.chunks_exact(WORD);
    let mut base = 0;
    for w in &mut words {
        let x = u64::from_le_bytes(<[u8; WORD]>::try_from(w).unwrap_or_default()) ^ pattern;
        // The lowest flagged byte is the first zero byte of `x`.
        let zero = x.wrapping_sub(LO) & !x & HI;
        if zero != 0 {
            return Some(base + (zero.trailing_zeros() / 8) as usize);
        }
        base += WORD;
    }
    words
        .remainder()
        .iter()
        .position(|&b| b == needle)
        .map(|p| base + p)
}

/// The lines of a text (without their `\n`; a final line without `\n`
/// included, no empty piece after a final `\n`).
#[derive(Debug, Clone)]
pub(crate) struct Lines<'a>(pub &'a [u8]);

impl<'a> Iterator for Lines<'a> {
    type Item = &'a [u8];

    #[inline]
    fn next(&mut self) -> Option<&'a [u8]> {
        if self.0.is_empty() {
            return None;
        }
        let (line, rest) = match find_byte(self.0, b'\n') {
            Some(p) => (self.0.get(..p)?, self.0.get(p + 1..)?),
            None => (self.0, &[][..]),
        };
        self.0 = rest;
        Some(line)
    }
}

/// Whitespace-separated tokens of a line (space, tab, `\r` and other
/// control bytes), optionally also split at `,` and `;`.
#[derive(Debug, Clone)]
pub(crate) struct Tokens<'a> {
    rest: &'a [u8],
    commas: bool,
}

impl<'a> Tokens<'a> {
    /// Tokens split at whitespace.
    pub(crate) fn new(line: &'a [u8]) -> Self {
        Self {
            rest: line,
            commas: false,
        }
    }

    /// Tokens split at whitespace, `,` and `;`.
    pub(crate) fn with_commas(line: &'a [u8]) -> Self {
        Self {
            rest: line,
            commas: true,
        }
    }

    /// Separators: space and every control byte (tab, `\r`, ...), plus
    /// `,` and `;` when asked.
    #[inline]
    fn is_sep(&self, b: u8) -> bool {
        b <= b' ' || (self.commas && (b == b',' || b == b';'))
    }
}

impl<'a> Tokens<'a> {
    /// The fast-path value of the next token, consumed only on success.
    #[inline]
    fn fast_next(&mut self) -> Option<f64> {
        let start = self.rest.iter().position(|&b| !self.is_sep(b))?;
        let tail = self.rest.get(start..)?;
        let (neg, m, e, used) = decimal_prefix(tail)?;
        if tail.get(used).is_some_and(|&b| !self.is_sep(b)) {
            return None;
        }
        let v = fast_value(neg, m, e)?;
        self.rest = tail.get(used..).unwrap_or_default();
        Some(v)
    }

    /// The next token as `f64`: `None` at the end of the line, `Err(token)`
    /// when it is not a number.
    #[inline]
    pub(crate) fn next_f64(&mut self) -> Option<std::result::Result<f64, &'a [u8]>> {
        if let Some(v) = self.fast_next() {
            return Some(Ok(v));
        }
        let tok = self.next()?;
        Some(parse_f64(tok).ok_or(tok))
    }

    /// The next token as `f32` (correctly rounded), like [`Tokens::next_f64`].
    #[inline]
    pub(crate) fn next_f32(&mut self) -> Option<std::result::Result<f32, &'a [u8]>> {
        let saved = self.rest;
        if let Some(v) = self.fast_next().and_then(narrow) {
            return Some(Ok(v));
        }
        self.rest = saved;
        let tok = self.next()?;
        Some(parse_f32(tok).ok_or(tok))
    }
}

impl<'a> Iterator for Tokens<'a> {
    type Item = &'a [u8];

    #[inline]
    fn next(&mut self) -> Option<&'a [u8]> {
        let start = self.rest.iter().position(|&b| !self.is_sep(b))?;
        let tail = self.rest.get(start..).unwrap_or_default();
        let len = tail
            .iter()
            .position(|&b| self.is_sep(b))
            .unwrap_or(tail.len());
        let (tok, rest) = tail.split_at(len);
        self.rest = rest;
        Some(tok)
    }
}

/// True when a line has only whitespace.
#[inline]
pub(crate) fn is_blank(line: &[u8]) -> bool {
    line.iter().all(u8::is_ascii_whitespace)
}

/// A token for error messages (at most 32 characters, lossy UTF-8).
pub(crate) fn show(tok: &[u8]) -> String {
    const MAX: usize = 32;
    let s = String::from_utf8_lossy(tok.get(..MAX).unwrap_or(tok));
    if tok.len() > MAX {
        format!("{s}...")
    } else {
        s.into_owned()
    }
}

/// The error "expected N values, found M" at a line.
pub(crate) fn count_error(line_no: u64, expected: usize, found: usize) -> ParseError {
    ParseError::new(
        Location::Line(line_no),
        format!("expected {expected} values, found {found}"),
    )
}

/// Exact powers of ten as `f64` (10^0 ..= 10^22).
const POW10_F64: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];
/// Largest integer all of whose predecessors are exact in `f64`.
const F64_EXACT_INT: u64 = 1 << 53;
/// Significant decimal digits the fast path accumulates.
const MAX_FAST_DIGITS: u32 = 19;
/// Exponent magnitude beyond which the fast path gives up.
const MAX_FAST_EXP: i64 = 1000;

/// The plain decimal `[+-]digits[.digits][(e|E)[+-]digits]` at the start of
/// `s` as (negative, mantissa, exponent of ten, bytes used), when it has at
/// most 19 digits (leading zeros included).
#[inline(always)]
fn decimal_prefix(s: &[u8]) -> Option<(bool, u64, i64, usize)> {
    let (neg, mut i) = match s.first()? {
        b'-' => (true, 1),
        b'+' => (false, 1),
        _ => (false, 0),
    };
    let mut m: u64 = 0;
    // Wrapping arithmetic: with more than 19 digits the result is
    // discarded below.
    let int_start = i;
    while let Some(&c) = s.get(i) {
        let d = c.wrapping_sub(b'0');
        if d >= 10 {
            break;
        }
        m = m.wrapping_mul(10).wrapping_add(u64::from(d));
        i += 1;
    }
    let mut digits = i - int_start;
    let mut exp: i64 = 0;
    if s.get(i) == Some(&b'.') {
        i += 1;
        let frac_start = i;
        while let Some(&c) = s.get(i) {
            let d = c.wrapping_sub(b'0');
            if d >= 10 {
                break;
            }
            m = m.wrapping_mul(10).wrapping_add(u64::from(d));
            i += 1;
        }
        digits += i - frac_start;
        exp = -((i - frac_start) as i64);
    }
    if digits == 0 || digits > MAX_FAST_DIGITS as usize {
        return None;
    }
    if let Some(b'e' | b'E') = s.get(i) {
        i += 1;
        let eneg = match s.get(i) {
            Some(b'-') => {
                i += 1;
                true
            }
            Some(b'+') => {
                i += 1;
                false
            }
            _ => false,
        };
        let mut e: i64 = 0;
        let exp_start = i;
        while let Some(&c) = s.get(i) {
            let d = c.wrapping_sub(b'0');
            if d >= 10 {
                break;
            }
            e = (e * 10 + i64::from(d)).min(MAX_FAST_EXP * 10);
            i += 1;
        }
        if i == exp_start {
            return None;
        }
        exp += if eneg { -e } else { e };
    }
    Some((neg, m, exp, i))
}

/// The correctly rounded `f64` of mantissa x 10^exponent when both are
/// exact in `f64` (Clinger's fast path).
#[inline]
fn fast_value(neg: bool, m: u64, e: i64) -> Option<f64> {
    if m > F64_EXACT_INT {
        return None;
    }
    let v = m as f64;
    let v = if m == 0 {
        0.0
    } else if e >= 0 {
        v * POW10_F64.get(e as usize)?
    } else {
        v / POW10_F64.get(e.unsigned_abs() as usize)?
    };
    Some(if neg { -v } else { v })
}

/// The correctly rounded `f64` of a plain decimal with few digits.
#[inline]
fn fast_f64(s: &[u8]) -> Option<f64> {
    let (neg, m, e, used) = decimal_prefix(s)?;
    if used != s.len() {
        return None;
    }
    fast_value(neg, m, e)
}

/// `f64` to `f32` when that double rounding is exact (see [`parse_f32`]).
#[inline]
fn narrow(v: f64) -> Option<f32> {
    (v == 0.0 || v.to_bits() & F32_DROPPED_BITS != F32_HALFWAY).then_some(v as f32)
}

/// Parse a decimal number (correctly rounded; also `nan`, `inf`).
#[inline]
pub(crate) fn parse_f64(s: &[u8]) -> Option<f64> {
    fast_f64(s).or_else(|| std::str::from_utf8(s).ok()?.parse::<f64>().ok())
}

/// Low bits of an `f64` significand below `f32` precision.
const F32_DROPPED_BITS: u64 = (1 << 29) - 1;
/// Those bits for a value exactly halfway between two `f32`.
const F32_HALFWAY: u64 = 1 << 28;

/// Parse a decimal number as `f32` (correctly rounded; also `nan`, `inf`).
///
/// The fast path rounds the correctly rounded `f64` to `f32`; that double
/// rounding is exact unless the `f64` lies exactly halfway between two
/// `f32` (its magnitude is within the normal `f32` range here), in which
/// case the standard parser decides.
#[inline]
pub(crate) fn parse_f32(s: &[u8]) -> Option<f32> {
    if let Some(v) = fast_f64(s).and_then(narrow) {
        return Some(v);
    }
    std::str::from_utf8(s).ok()?.parse::<f32>().ok()
}

/// Write `n` items in order: `encode(range, buf)` appends the encoding of
/// the items in `range` to `buf`; chunks of `chunk` items are encoded in
/// parallel (in batches) and written in order, so the output does not
/// depend on the number of threads.
pub(crate) fn write_chunked<W, F>(
    w: &mut W,
    n: usize,
    chunk: usize,
    encode: F,
) -> std::io::Result<()>
where
    W: Write + ?Sized,
    F: Fn(Range<usize>, &mut Vec<u8>) + Sync,
{
    let chunk = chunk.max(1);
    let ranges: Vec<Range<usize>> = (0..n.div_ceil(chunk))
        .map(|k| k * chunk..((k + 1) * chunk).min(n))
        .collect();
    for batch in ranges.chunks(WRITE_BATCH) {
        let bufs: Vec<Vec<u8>> = batch
            .par_iter()
            .map(|r| {
                let mut buf = Vec::new();
                encode(r.clone(), &mut buf);
                buf
            })
            .collect();
        for b in &bufs {
            w.write_all(b)?;
        }
    }
    Ok(())
}

/// An `InvalidInput` I/O error for a cloud whose attributes do not have one
/// entry per point.
pub(crate) fn check_cloud(cloud: &PointCloud) -> std::io::Result<()> {
    cloud
        .validate()
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e.to_string()))
}

/// Append the shortest round-trip decimal form of a position coordinate at
/// the given precision.
#[inline]
pub(crate) fn push_coord(buf: &mut Vec<u8>, v: f64, precision: Precision) {
    match precision {
        Precision::F64 => push_f64(buf, v),
        Precision::F32 => push_f32(buf, v as f32),
    }
}

/// Magnitudes from which floats are written with an exponent.
const EXP_ABOVE: f64 = 1e16;
/// Magnitudes below which (non-zero) floats are written with an exponent.
const EXP_BELOW: f64 = 1e-4;

/// Append the shortest decimal form that parses back to `v` (with an
/// exponent for very large or small magnitudes; `NaN`, `inf`, `-inf`).
#[inline]
pub(crate) fn push_f64(buf: &mut Vec<u8>, v: f64) {
    let a = v.abs();
    if a.is_finite() && a != 0.0 && !(EXP_BELOW..EXP_ABOVE).contains(&a) {
        let _ = write!(buf, "{v:e}");
    } else {
        push_display(buf, v);
    }
}

/// [`push_f64`] for `f32` (shortest form at single precision).
#[inline]
pub(crate) fn push_f32(buf: &mut Vec<u8>, v: f32) {
    let a = f64::from(v.abs());
    if a.is_finite() && a != 0.0 && !(EXP_BELOW..EXP_ABOVE).contains(&a) {
        let _ = write!(buf, "{v:e}");
    } else {
        push_display(buf, v);
    }
}

/// Append `v`'s `Display` form (for floats: the shortest string that parses
/// back to the same value).
#[inline]
pub(crate) fn push_display<T: std::fmt::Display>(buf: &mut Vec<u8>, v: T) {
    // Writing into a Vec cannot fail.
    let _ = write!(buf, "{v}");
}

#[cfg(test)]
pub(crate) mod testutil {
    //! Test support shared by the point-cloud readers' tests.

    use super::*;
    use proptest::prelude::*;
    use proptest::test_runner::{Config, RngSeed};

    pub use skyloc_core::testing::fuzz_cases;
    /// Fixed proptest seed (tests are deterministic).
    pub const SEED: u64 = 0x5eed_c10d;

    /// Proptest configuration: fixed seed, no persistence files, `cases`.
    pub fn config(cases: u32) -> Config {
        Config {
            cases,
            rng_seed: RngSeed::Fixed(SEED),
            failure_persistence: None,
            ..Config::default()
        }
    }

    /// Configuration of fuzz tests.
    pub fn fuzz_config() -> Config {
        Config {
            max_shrink_iters: 256,
            ..config(fuzz_cases())
        }
    }

    /// A coordinate: mostly moderate values, sometimes extreme ones.
    pub fn coord() -> impl Strategy<Value = f64> {
        prop_oneof![
            4 => -1.0e4..1.0e4f64,
            2 => -1.0e7..1.0e7f64,
            1 => prop::num::f64::NORMAL | prop::num::f64::SUBNORMAL | prop::num::f64::ZERO,
            1 => (-1000i32..1000).prop_map(f64::from),
        ]
    }

    fn small_f32() -> impl Strategy<Value = f32> {
        prop_oneof![
            3 => -1.0e4..1.0e4f32,
            1 => prop::num::f32::NORMAL | prop::num::f32::ZERO,
        ]
    }

    /// A random cloud of up to `max` points with random attributes.
    pub fn cloud(max: usize) -> impl Strategy<Value = PointCloud> {
        (0..=max).prop_flat_map(|n| {
            (
                prop::collection::vec([coord(), coord(), coord()], n),
                prop::option::of(prop::collection::vec(any::<[u16; 3]>(), n)),
                prop::option::of(prop::collection::vec(small_f32(), n)),
                prop::option::of(prop::collection::vec(
                    [-1.0f32..1.0, -1.0f32..1.0, -1.0f32..1.0],
                    n,
                )),
                prop::option::of(prop::collection::vec(any::<u8>(), n)),
            )
                .prop_map(|(positions, colors, intensity, normals, classification)| {
                    PointCloud {
                        positions,
                        colors,
                        intensity,
                        normals,
                        classification,
                        crs: None,
                    }
                })
        })
    }

    /// One mutation of a byte string.
    #[derive(Debug, Clone)]
    pub enum Mutation {
        /// Flip one bit (byte index, bit number).
        Flip(prop::sample::Index, u8),
        /// Overwrite a byte.
        Set(prop::sample::Index, u8),
        /// Truncate at an index.
        Truncate(prop::sample::Index),
        /// Insert bytes at an index.
        Insert(prop::sample::Index, Vec<u8>),
        /// Replace one run of ASCII digits in the header with a number.
        Number(prop::sample::Index, String),
        /// Remove a range of bytes.
        Remove(prop::sample::Index, u8),
    }

    fn number() -> impl Strategy<Value = String> {
        prop_oneof![
            Just("0".to_string()),
            Just("1".to_string()),
            Just("-1".to_string()),
            Just("4294967295".to_string()),
            Just("4294967296".to_string()),
            Just("18446744073709551615".to_string()),
            Just("99999999999999999999999".to_string()),
            Just("2.5".to_string()),
            Just("nan".to_string()),
            any::<u32>().prop_map(|v| v.to_string()),
            (0u32..100).prop_map(|v| v.to_string()),
        ]
    }

    /// A random mutation.
    pub fn mutation() -> impl Strategy<Value = Mutation> {
        prop_oneof![
            (any::<prop::sample::Index>(), 0u8..8).prop_map(|(i, b)| Mutation::Flip(i, b)),
            (any::<prop::sample::Index>(), any::<u8>()).prop_map(|(i, b)| Mutation::Set(i, b)),
            any::<prop::sample::Index>().prop_map(Mutation::Truncate),
            (
                any::<prop::sample::Index>(),
                prop::collection::vec(any::<u8>(), 1..8)
            )
                .prop_map(|(i, b)| Mutation::Insert(i, b)),
            (any::<prop::sample::Index>(), number()).prop_map(|(i, s)| Mutation::Number(i, s)),
            (any::<prop::sample::Index>(), 1u8..16).prop_map(|(i, k)| Mutation::Remove(i, k)),
        ]
    }

    /// Apply mutations; `header_len` bounds where header numbers are
    /// looked for.
    pub fn mutate(mut bytes: Vec<u8>, header_len: usize, muts: &[Mutation]) -> Vec<u8> {
        for m in muts {
            let len = bytes.len();
            match m {
                Mutation::Flip(i, bit) if len > 0 => bytes[i.index(len)] ^= 1 << bit,
                Mutation::Set(i, b) if len > 0 => bytes[i.index(len)] = *b,
                Mutation::Truncate(i) => bytes.truncate(i.index(len + 1)),
                Mutation::Insert(i, b) => {
                    let at = i.index(len + 1);
                    bytes.splice(at..at, b.iter().copied());
                }
                Mutation::Remove(i, k) if len > 0 => {
                    let at = i.index(len);
                    let end = (at + usize::from(*k)).min(len);
                    bytes.drain(at..end);
                }
                Mutation::Number(i, s) => {
                    let head = &bytes[..header_len.min(len)];
                    let mut runs = Vec::new();
                    let mut k = 0;
                    while k < head.len() {
                        if head[k].is_ascii_digit() {
                            let start = k;
                            while k < head.len() && head[k].is_ascii_digit() {
                                k += 1;
                            }
                            runs.push(start..k);
                        } else {
                            k += 1;
                        }
                    }
                    if !runs.is_empty() {
                        let r = runs[i.index(runs.len())].clone();
                        bytes.splice(r, s.bytes());
                    }
                }
                _ => {}
            }
        }
        bytes
    }

    /// Position of the end of the header (`needle` included), or the length.
    pub fn header_end(bytes: &[u8], needle: &[u8]) -> usize {
        bytes
            .windows(needle.len())
            .position(|w| w == needle)
            .map_or(bytes.len(), |p| p + needle.len())
    }

    /// The cloud with colours brought to 8-bit precision (what PLY/PCD/XYZ
    /// keep).
    pub fn colors_8bit(mut cloud: PointCloud) -> PointCloud {
        if let Some(c) = cloud.colors.as_mut() {
            for v in c.iter_mut().flatten() {
                *v = PointCloud::color8_to_16(PointCloud::color16_to_8(*v));
            }
        }
        cloud
    }

    /// Positions cast to f32 (for comparisons at single precision).
    pub fn positions_f32(cloud: &PointCloud) -> Vec<[f32; 3]> {
        cloud
            .positions
            .iter()
            .map(|p| p.map(|v| v as f32))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::testutil::*;
    use super::*;
    use crate::Error;
    use crate::pointcloud::*;
    use proptest::prelude::*;
    use std::path::Path;

    #[test]
    fn number_parsing_matches_std() {
        for s in [
            "0",
            "-0",
            "1",
            "+1",
            "1.",
            ".5",
            "-.5",
            "0.1",
            "3.14159",
            "1e10",
            "1E-10",
            "1.5e+3",
            "123456789012345678",
            "1234567890123456789012",
            "0.000000000000000000001",
            "4.9e-324",
            "1.7976931348623157e308",
            "1e400",
            "nan",
            "-nan",
            "inf",
            "-inf",
            "NaN",
            "2.2250738585072014e-308",
            "9007199254740993",
            "0.30000000000000004",
        ] {
            let got = parse_f64(s.as_bytes()).unwrap();
            let want: f64 = s.parse().unwrap();
            assert!(
                got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                "{s}: {got} vs {want}"
            );
            let got = parse_f32(s.as_bytes()).unwrap();
            let want: f32 = s.parse().unwrap();
            assert!(
                got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                "{s}: {got} vs {want}"
            );
        }
        for bad in [
            "", "-", ".", "e5", "1e", "1.2.3", "abc", "1,5", "--1", "0x10",
        ] {
            assert!(parse_f64(bad.as_bytes()).is_none(), "{bad}");
            assert!(parse_f32(bad.as_bytes()).is_none(), "{bad}");
        }
    }

    proptest! {
        #![proptest_config(config(2000))]
        #[test]
        fn number_parsing_round_trips(v in any::<f64>(), w in any::<f32>()) {
            let s = v.to_string();
            let back = parse_f64(s.as_bytes()).unwrap();
            prop_assert!(back.to_bits() == v.to_bits() || v.is_nan() && back.is_nan());
            let s = format!("{v:e}");
            let back = parse_f64(s.as_bytes()).unwrap();
            prop_assert!(back.to_bits() == v.to_bits() || v.is_nan() && back.is_nan());
            let s = w.to_string();
            let back = parse_f32(s.as_bytes()).unwrap();
            prop_assert!(back.to_bits() == w.to_bits() || w.is_nan() && back.is_nan());
        }
    }

    proptest! {
        #![proptest_config(config(20000))]
        #[test]
        fn f32_parsing_matches_std(m in 0u64..10_000_000_000, e in -25i32..25, neg in any::<bool>()) {
            let s = format!("{}{m}e{e}", if neg { "-" } else { "" });
            let want: f32 = s.parse().unwrap();
            prop_assert_eq!(parse_f32(s.as_bytes()).unwrap().to_bits(), want.to_bits(), "{}", s);
            let want: f64 = s.parse().unwrap();
            prop_assert_eq!(parse_f64(s.as_bytes()).unwrap().to_bits(), want.to_bits(), "{}", s);
        }
    }

    #[test]
    fn f32_halfway_cases() {
        // 1 + 2^-24 is halfway between two f32; nudges either side.
        for s in [
            "1.000000059604644775390625",
            "16777217",
            "16777217.0000001",
            "16777216.9999999",
            "33554434e-1",
            "0.500000029802322387695312",
        ] {
            let want: f32 = s.parse().unwrap();
            assert_eq!(
                parse_f32(s.as_bytes()).unwrap().to_bits(),
                want.to_bits(),
                "{s}"
            );
        }
    }

    #[test]
    fn lines_and_bytes() {
        let text = b"a\nbb\n\nccccccccccccccccc\nd";
        let l: Vec<&[u8]> = Lines(text).collect();
        assert_eq!(l, vec![&b"a"[..], b"bb", b"", b"ccccccccccccccccc", b"d"]);
        assert_eq!(Lines(b"x\n").count(), 1);
        assert_eq!(Lines(b"").count(), 0);
        for n in 0..40 {
            let mut v = vec![b'a'; n];
            assert_eq!(find_byte(&v, b'\n'), None);
            for k in 0..n {
                v[k] = b'\n';
                assert_eq!(
                    find_byte(&v, b'\n'),
                    Some(k.min(v.iter().position(|&b| b == b'\n').unwrap()))
                );
            }
            v.fill(0x8a);
            assert_eq!(find_byte(&v, b'\n'), None);
        }
    }

    #[test]
    fn tokens_parse_numbers() {
        let mut t = Tokens::new(b" 1.5 -2e3\t0.1 x7 nan 123456789012345678901 3.");
        assert_eq!(t.next_f64(), Some(Ok(1.5)));
        assert_eq!(t.next_f32(), Some(Ok(-2000.0)));
        assert_eq!(t.next_f32(), Some(Ok(0.1f32)));
        assert_eq!(t.next_f64(), Some(Err(&b"x7"[..])));
        assert!(t.next_f64().unwrap().unwrap().is_nan());
        assert_eq!(t.next_f64(), Some(Ok(123456789012345678901.0)));
        assert_eq!(t.next_f64(), Some(Ok(3.0)));
        assert_eq!(t.next_f64(), None);
        let mut t = Tokens::with_commas(b"1,2;3, 4 ,5.5e");
        let v: Vec<_> = std::iter::from_fn(|| t.next_f64()).collect();
        assert_eq!(
            v,
            vec![Ok(1.0), Ok(2.0), Ok(3.0), Ok(4.0), Err(&b"5.5e"[..])]
        );
    }

    #[test]
    fn tokens_split() {
        let t: Vec<&[u8]> = Tokens::new(b"  1 2\t3\r").collect();
        assert_eq!(t, vec![&b"1"[..], b"2", b"3"]);
        let t: Vec<&[u8]> = Tokens::with_commas(b"1, 2,3;4").collect();
        assert_eq!(t, vec![&b"1"[..], b"2", b"3", b"4"]);
        assert_eq!(Tokens::new(b" \t ").count(), 0);
    }

    #[test]
    fn half_floats() {
        assert_eq!(f16_to_f64(0x3c00), 1.0);
        assert_eq!(f16_to_f64(0xc000), -2.0);
        assert_eq!(f16_to_f64(0x7bff), 65504.0);
        assert_eq!(f16_to_f64(0x0001), 2f64.powi(-24));
        assert!(f16_to_f64(0x7c00).is_infinite());
        assert!(f16_to_f64(0x7e00).is_nan());
    }

    #[test]
    fn colors_convert() {
        assert_eq!(color_from_f64(Kind::U8, 255.0), 65535);
        assert_eq!(color_from_f64(Kind::I32, 300.0), 65535);
        assert_eq!(color_from_f64(Kind::I32, 1.0), 257);
        assert_eq!(color_from_f64(Kind::F32, 0.5), 32768);
        assert_eq!(color_from_f64(Kind::F32, 2.0), 65535);
        assert_eq!(color_from_f64(Kind::U16, 1234.0), 1234);
        assert_eq!(color_from_f64(Kind::I8, -5.0), 0);
        assert_eq!(color_from_f64(Kind::F64, f64::NAN), 0);
        assert_eq!(unpack_rgb(pack_rgb([257, 514, 65535])), [257, 514, 65535]);
        assert_eq!(unpack_rgb(0x00ff_8001), [65535, 128 * 257, 257]);
    }

    #[test]
    fn parallel_lines_give_line_numbers_and_stop() {
        let mut text = Vec::new();
        for i in 0..300_000 {
            text.extend_from_slice(format!("{i} 0 0\n").as_bytes());
        }
        text.extend_from_slice(b"bad\n");
        let parse = |line: &[u8], no: u64, cols: &mut Columns| {
            let mut r = Record::default();
            let toks: Vec<&[u8]> = Tokens::new(line).collect();
            if toks.len() != 3 {
                return Err(count_error(no, 3, toks.len()));
            }
            r.pos[0] = parse_f64(toks[0]).unwrap();
            cols.push(&r);
            Ok(())
        };
        let e = parse_lines(&text, 1, Has::default(), usize::MAX, parse).unwrap_err();
        assert_eq!(e.to_string(), "line 300001: expected 3 values, found 1");
        let c = parse_lines(&text, 1, Has::default(), 300_000, parse).unwrap();
        assert_eq!(c.len(), 300_000);
        let cloud = c.into_cloud(None);
        assert!(
            cloud
                .positions
                .iter()
                .enumerate()
                .all(|(i, p)| p[0] == i as f64)
        );
    }

    #[test]
    fn sniffing_and_extensions() {
        assert_eq!(Format::sniff(b"ply\nformat ascii 1.0\n"), Some(Format::Ply));
        assert_eq!(
            Format::sniff(b"# .PCD v0.7\nVERSION 0.7\n"),
            Some(Format::Pcd)
        );
        assert_eq!(
            Format::sniff(b"VERSION .5\nFIELDS x y z\n"),
            Some(Format::Pcd)
        );
        assert_eq!(Format::sniff(b"\x93NUMPY\x01\x00"), Some(Format::Npy));
        let mut las = b"LASF".to_vec();
        las.resize(200, 0);
        assert_eq!(Format::sniff(&las), Some(Format::Las));
        las[LAS_POINT_FORMAT_OFFSET] = 0x83;
        assert_eq!(Format::sniff(&las), Some(Format::Laz));
        assert_eq!(Format::sniff(b"1 2 3\n"), None);
        for (name, f) in [
            ("a.PLY", Format::Ply),
            ("a.pcd", Format::Pcd),
            ("a.las", Format::Las),
            ("a.laz", Format::Laz),
            ("a.xyz", Format::Xyz),
            ("a.txt", Format::Xyz),
            ("a.pts", Format::Xyz),
            ("a.csv", Format::Xyz),
            ("a.npy", Format::Npy),
        ] {
            assert_eq!(Format::from_extension(Path::new(name)), Some(f), "{name}");
        }
        assert_eq!(Format::from_extension(Path::new("a.obj")), None);
    }

    #[test]
    fn read_write_dispatch() {
        let dir = tempfile::tempdir().unwrap();
        let cloud = PointCloud {
            positions: vec![[1.5, -2.25, 1e6 + 0.123], [0.1, 0.2, 0.3]],
            colors: Some(vec![[257, 0, 65535], [514, 771, 1028]]),
            ..PointCloud::default()
        };
        let opts = WriteOptions::default();
        for name in ["a.ply", "a.pcd", "a.xyz", "a.csv", "a.npy", "a.txt"] {
            let p = dir.path().join(name);
            write(&p, &cloud, &opts).unwrap();
            let back = read(&p).unwrap();
            assert_eq!(back.positions, cloud.positions, "{name}");
            if name != "a.npy" {
                assert_eq!(back.colors, cloud.colors, "{name}");
            }
        }
        // Content wins over a misleading extension.
        let p = dir.path().join("a.ply");
        let q = dir.path().join("renamed.txt");
        std::fs::rename(&p, &q).unwrap();
        assert_eq!(read(&q).unwrap().positions, cloud.positions);
        // Unsupported and errors name the file.
        let e = write(&dir.path().join("a.las"), &cloud, &opts).unwrap_err();
        assert!(matches!(e, Error::Unsupported { .. }), "{e}");
        let e = write(&dir.path().join("a.obj"), &cloud, &opts).unwrap_err();
        assert!(matches!(e, Error::Unsupported { .. }), "{e}");
        let odd = dir.path().join("a.bin");
        std::fs::write(&odd, b"\x00\x01\x02").unwrap();
        let e = read(&odd).unwrap_err();
        assert!(matches!(e, Error::Unsupported { .. }), "{e}");
        let bad = dir.path().join("bad.ply");
        std::fs::write(&bad, b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n4 5\n").unwrap();
        let e = read(&bad).unwrap_err().to_string();
        assert!(
            e.contains("bad.ply") && e.contains("line 9: expected 3 values, found 2"),
            "{e}"
        );
        let mut broken = cloud.clone();
        broken.intensity = Some(vec![1.0]);
        let e = write(&dir.path().join("b.ply"), &broken, &opts).unwrap_err();
        assert!(matches!(e, Error::InvalidArgument(_)), "{e}");
    }
}

//! NumPy `.npy` arrays of points (format versions 1, 2 and 3).
//!
//! Reading accepts a 2-D array of shape `(N, k)` with `k >= 3` (the first
//! three columns are x, y, z), in C or Fortran order, of dtype `f2`, `f4`,
//! `f8` or an integer type (`i1 u1 i2 u2 i4 u4 i8 u8`), little- or
//! big-endian. Writing produces an `(N, 3)` C-order array of `<f8`
//! (or `<f4` with [`Precision::F32`]), version 1.0. NPY holds positions
//! only.

use super::PointCloud;
use super::io::{self, Field, Kind, Layout};
use super::ply::Precision;
use crate::{Location, ParseError};
use std::io::Write;

/// The magic string that starts every `.npy` file.
pub(crate) const MAGIC: &[u8] = b"\x93NUMPY";
/// Offset of the major version byte.
const VERSION_OFFSET: usize = 6;
/// Offset of the header length (after magic and version).
const HEADER_LEN_OFFSET: usize = 8;
/// NumPy aligns the data start to this many bytes.
const ALIGN: usize = 64;

/// The dtype of an array (`descr`) as (kind, big endian).
fn parse_descr(descr: &str) -> Option<(Kind, bool)> {
    let mut chars = descr.chars();
    let order = chars.next()?;
    let big_endian = match order {
        '<' | '=' | '|' => false,
        '>' => true,
        _ => return None,
    };
    let kind = match chars.as_str() {
        "f2" => Kind::F16,
        "f4" => Kind::F32,
        "f8" => Kind::F64,
        "i1" => Kind::I8,
        "u1" => Kind::U8,
        "i2" => Kind::I16,
        "u2" => Kind::U16,
        "i4" => Kind::I32,
        "u4" => Kind::U32,
        "i8" => Kind::I64,
        "u8" => Kind::U64,
        _ => return None,
    };
    Some((kind, big_endian))
}

/// The value text after `'key':` in a Python dict literal.
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    for quote in ['\'', '"'] {
        let pat = format!("{quote}{key}{quote}");
        if let Some(i) = header.find(&pat) {
            let rest = header.get(i + pat.len()..)?.trim_start();
            return rest.strip_prefix(':').map(str::trim_start);
        }
    }
    None
}

/// Parse a `.npy` file held in memory.
pub fn read_bytes(bytes: &[u8]) -> Result<PointCloud, ParseError> {
    if !bytes.starts_with(MAGIC) {
        return Err(ParseError::new(
            Location::Byte(0),
            "not an NPY file (no \\x93NUMPY magic)",
        ));
    }
    let major = *bytes.get(VERSION_OFFSET).ok_or_else(|| {
        ParseError::new(
            Location::Byte(VERSION_OFFSET as u64),
            "NPY header truncated",
        )
    })?;
    let len_size = match major {
        1 => 2,
        2 | 3 => 4,
        v => {
            return Err(ParseError::new(
                Location::Byte(VERSION_OFFSET as u64),
                format!("unsupported NPY format version {v}"),
            ));
        }
    };
    let len_bytes = bytes
        .get(HEADER_LEN_OFFSET..HEADER_LEN_OFFSET + len_size)
        .ok_or_else(|| {
            ParseError::new(
                Location::Byte(HEADER_LEN_OFFSET as u64),
                "NPY header truncated",
            )
        })?;
    let header_len = len_bytes
        .iter()
        .rev()
        .fold(0usize, |acc, &b| (acc << 8) | usize::from(b));
    let header_start = HEADER_LEN_OFFSET + len_size;
    let data_start = header_start + header_len;
    let header = bytes.get(header_start..data_start).ok_or_else(|| {
        ParseError::new(
            Location::Byte(HEADER_LEN_OFFSET as u64),
            format!(
                "NPY header of {header_len} bytes runs past the end of the file ({} bytes)",
                bytes.len()
            ),
        )
    })?;
    let at_header = Location::Byte(header_start as u64);
    let header = std::str::from_utf8(header)
        .map_err(|_| ParseError::new(at_header, "NPY header is not text"))?;
    let descr = dict_value(header, "descr")
        .and_then(|v| {
            let q = v.chars().next()?;
            let body = v.get(1..)?;
            body.split(q).next()
        })
        .ok_or_else(|| ParseError::new(at_header, "NPY header has no 'descr'"))?;
    let (kind, big_endian) = parse_descr(descr).ok_or_else(|| {
        ParseError::new(
            at_header,
            format!("unsupported NPY dtype `{descr}` (expected a float or integer type)"),
        )
    })?;
    let fortran = match dict_value(header, "fortran_order") {
        Some(v) if v.starts_with("True") => true,
        Some(v) if v.starts_with("False") => false,
        _ => {
            return Err(ParseError::new(
                at_header,
                "NPY header has no 'fortran_order' True/False",
            ));
        }
    };
    let shape_text = dict_value(header, "shape")
        .and_then(|v| v.strip_prefix('('))
        .and_then(|v| v.split(')').next())
        .ok_or_else(|| ParseError::new(at_header, "NPY header has no 'shape' tuple"))?;
    let shape: Vec<u64> = shape_text
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.trim_end_matches('L').parse::<u64>())
        .collect::<Result<_, _>>()
        .map_err(|_| ParseError::new(at_header, format!("invalid NPY shape ({shape_text})")))?;
    let [rows, cols] = shape[..] else {
        return Err(ParseError::new(
            at_header,
            format!("NPY array of shape ({shape_text}) is not 2-D (N, 3)"),
        ));
    };
    if cols < 3 {
        return Err(ParseError::new(
            at_header,
            format!("NPY array of shape ({shape_text}) has fewer than 3 columns"),
        ));
    }
    if rows == 0 {
        return Ok(PointCloud::default());
    }
    let item = kind.size() as u128;
    let need = u128::from(rows) * u128::from(cols) * item;
    let have = bytes.len().saturating_sub(data_start);
    if need > have as u128 {
        return Err(ParseError::new(
            Location::Byte(data_start as u64),
            format!("array data truncated: need {need} bytes, have {have}"),
        ));
    }
    // Bounded by the file size now.
    let (n, k, item) = (rows as usize, cols as usize, item as usize);
    let field = |col: usize| {
        let (base, step) = if fortran {
            (data_start + col * n * item, item)
        } else {
            (data_start + col * item, k * item)
        };
        Field {
            base,
            step,
            kind,
            big_endian,
        }
    };
    let layout = Layout::positions([field(0), field(1), field(2)]);
    if !layout.fits(n, bytes.len()) {
        return Err(ParseError::new(
            Location::Byte(data_start as u64),
            format!("array data truncated: need {need} bytes, have {have}"),
        ));
    }
    Ok(io::decode(bytes, n, &layout))
}

/// Write the positions of `cloud` as an `(N, 3)` C-order `.npy` array of
/// `<f8` ([`Precision::F64`]) or `<f4` ([`Precision::F32`]).
pub fn write<W: Write + ?Sized>(
    w: &mut W,
    cloud: &PointCloud,
    precision: Precision,
) -> std::io::Result<()> {
    let descr = match precision {
        Precision::F32 => "<f4",
        Precision::F64 => "<f8",
    };
    let mut header = format!(
        "{{'descr': '{descr}', 'fortran_order': False, 'shape': ({}, 3), }}",
        cloud.len()
    );
    let prefix = HEADER_LEN_OFFSET + 2;
    let padded = (prefix + header.len() + 1).div_ceil(ALIGN) * ALIGN;
    while prefix + header.len() + 1 < padded {
        header.push(' ');
    }
    header.push('\n');
    let header_len =
        u16::try_from(header.len()).map_err(|_| std::io::Error::other("NPY header too long"))?;
    w.write_all(MAGIC)?;
    w.write_all(&[1, 0])?;
    w.write_all(&header_len.to_le_bytes())?;
    w.write_all(header.as_bytes())?;
    io::write_chunked(w, cloud.len(), io::POINT_CHUNK, |range, buf| {
        for p in cloud.positions.get(range).unwrap_or_default() {
            for v in p {
                match precision {
                    Precision::F32 => buf.extend_from_slice(&(*v as f32).to_le_bytes()),
                    Precision::F64 => buf.extend_from_slice(&v.to_le_bytes()),
                }
            }
        }
    })
}

#[cfg(test)]
mod tests {
    use super::super::io::testutil::*;
    use super::*;
    use proptest::prelude::*;

    fn npy(version: u8, descr: &str, fortran: bool, shape: &str, data: &[u8]) -> Vec<u8> {
        let header = format!(
            "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape}, }}\n",
            if fortran { "True" } else { "False" }
        );
        let mut out = MAGIC.to_vec();
        out.extend_from_slice(&[version, 0]);
        if version == 1 {
            out.extend_from_slice(&(header.len() as u16).to_le_bytes());
        } else {
            out.extend_from_slice(&(header.len() as u32).to_le_bytes());
        }
        out.extend_from_slice(header.as_bytes());
        out.extend_from_slice(data);
        out
    }

    #[test]
    fn dtypes_orders_and_columns() {
        // 2 points x 4 columns: values r*10 + c.
        let vals: Vec<f64> = (0..2)
            .flat_map(|r| (0..4).map(move |c| f64::from(r * 10 + c)))
            .collect();
        let want = vec![[0.0, 1.0, 2.0], [10.0, 11.0, 12.0]];
        let c_le: Vec<u8> = vals.iter().flat_map(|v| v.to_le_bytes()).collect();
        assert_eq!(
            read_bytes(&npy(1, "<f8", false, "(2, 4)", &c_le))
                .unwrap()
                .positions,
            want
        );
        let c_be4: Vec<u8> = vals
            .iter()
            .flat_map(|v| (*v as f32).to_be_bytes())
            .collect();
        assert_eq!(
            read_bytes(&npy(2, ">f4", false, "(2, 4)", &c_be4))
                .unwrap()
                .positions,
            want
        );
        let fortran: Vec<u8> = (0..4)
            .flat_map(|c| (0..2).map(move |r| f64::from(r * 10 + c)))
            .flat_map(|v| v.to_le_bytes())
            .collect();
        assert_eq!(
            read_bytes(&npy(3, "<f8", true, "(2, 4)", &fortran))
                .unwrap()
                .positions,
            want
        );
        let half: Vec<u8> = [0x3c00u16, 0x4000, 0x4200]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        assert_eq!(
            read_bytes(&npy(1, "<f2", false, "(1, 3)", &half))
                .unwrap()
                .positions,
            vec![[1.0, 2.0, 3.0]]
        );
        let ints: Vec<u8> = [-1i32, 2, 3].iter().flat_map(|v| v.to_le_bytes()).collect();
        assert_eq!(
            read_bytes(&npy(1, "<i4", false, "(1, 3)", &ints))
                .unwrap()
                .positions,
            vec![[-1.0, 2.0, 3.0]]
        );
        assert!(
            read_bytes(&npy(1, "<f8", false, "(0, 3)", &[]))
                .unwrap()
                .is_empty()
        );
    }

    #[test]
    fn errors() {
        let e = read_bytes(&npy(1, "<f8", false, "(2, 3)", &[0; 40])).unwrap_err();
        assert!(
            e.to_string()
                .ends_with("array data truncated: need 48 bytes, have 40"),
            "{e}"
        );
        assert!(matches!(e.at, Location::Byte(_)));
        let e = read_bytes(&npy(1, "<f8", false, "(2, 2)", &[0; 32])).unwrap_err();
        assert!(e.to_string().contains("fewer than 3 columns"), "{e}");
        let e = read_bytes(&npy(1, "<f8", false, "(6,)", &[0; 48])).unwrap_err();
        assert!(e.to_string().contains("not 2-D"), "{e}");
        let e = read_bytes(&npy(1, "<c16", false, "(1, 3)", &[0; 48])).unwrap_err();
        assert!(
            e.to_string().contains("unsupported NPY dtype `<c16`"),
            "{e}"
        );
        let e = read_bytes(&npy(9, "<f8", false, "(1, 3)", &[0; 24])).unwrap_err();
        assert_eq!(e.to_string(), "byte 6: unsupported NPY format version 9");
        assert!(read_bytes(b"\x93NUMPY\x01\x00\xff\xff{").is_err());
        assert!(read_bytes(b"PK\x03\x04").is_err());
    }

    #[test]
    fn writer_header_is_aligned() {
        let cloud = PointCloud::from_positions(vec![[1.0, 2.0, 3.0]]);
        let mut out = Vec::new();
        write(&mut out, &cloud, Precision::F64).unwrap();
        assert_eq!(out.len(), 128 + 24);
        assert_eq!(out[127], b'\n');
        assert!(out.starts_with(
            b"\x93NUMPY\x01\x00v\x00{'descr': '<f8', 'fortran_order': False, 'shape': (1, 3), }"
        ));
    }

    proptest! {
        #![proptest_config(config(256))]
        #[test]
        fn round_trips(cloud in cloud(40)) {
            let mut out = Vec::new();
            write(&mut out, &cloud, Precision::F64).unwrap();
            prop_assert_eq!(read_bytes(&out).unwrap(), PointCloud::from_positions(cloud.positions.clone()));
            let mut out = Vec::new();
            write(&mut out, &cloud, Precision::F32).unwrap();
            prop_assert_eq!(positions_f32(&read_bytes(&out).unwrap()), positions_f32(&cloud));
        }
    }

    proptest! {
        #![proptest_config(fuzz_config())]
        #[test]
        fn fuzz_npy_no_panic(
            cloud in cloud(12),
            f32pos in any::<bool>(),
            muts in prop::collection::vec(mutation(), 1..6),
            random in prop::collection::vec(any::<u8>(), 0..128),
        ) {
            let mut out = Vec::new();
            write(&mut out, &cloud, if f32pos { Precision::F32 } else { Precision::F64 }).unwrap();
            let _ = read_bytes(&mutate(out, 64, &muts));
            let _ = read_bytes(&random);
            let mut prefixed = MAGIC.to_vec();
            prefixed.extend_from_slice(&random);
            let _ = read_bytes(&prefixed);
        }
    }
}

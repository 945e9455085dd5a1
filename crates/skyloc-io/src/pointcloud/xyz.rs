//! Plain-text point lists (`.xyz`, `.txt`, `.pts`, `.csv`): one point per
//! line, values separated by whitespace, `,` or `;`.
//!
//! Blank lines and comment lines (`#`, `//`, `%`) are skipped. Before the
//! first point there may be
//! * a header line of column names (a line whose first value is not a
//!   number, or a comment line naming `x`, `y` and `z`, like CloudCompare's
//!   `//X,Y,Z,R,G,B`): columns are then taken by name (`x y z`,
//!   `r g b`/`red green blue`, `nx ny nz`/`normal_x ...`,
//!   `intensity`/`i`, `classification`/`class`, case-insensitive);
//! * a single integer (the point count of `.pts` files), checked against
//!   the points that follow.
//!
//! A file with no point line (empty, only comments, only a header or a
//! count) is an error, as an empty file is in every other format.
//!
//! Without a header, the number of values on the first point line decides:
//! 3 `x y z`, 4 `x y z intensity`, 6 `x y z r g b`, 7 `x y z intensity r g
//! b` (`.pts`); any other count (at least 3) uses the first three as
//! `x y z`. Every point line must have as many values as the first.
//! Colours are 0..=255 values (rounded, clamped) scaled by 257.
//!
//! Writing produces `x y z` or, with colours, `x y z r g b` (8-bit), with
//! the shortest decimal form that reads back to the same value at the
//! chosen [`Precision`]. Intensity, normals and classification are not
//! written.

use super::PointCloud;
use super::io::{
    self, Columns, Has, Kind, Record, Role, Tokens, is_blank, parse_f64, set_role, show,
};
use super::ply::Precision;
use crate::{Location, ParseError};
use std::io::Write;

/// The role a column name gives.
fn role_of(name: &str) -> Option<Role> {
    Some(match name.to_ascii_lowercase().as_str() {
        "x" => Role::X,
        "y" => Role::Y,
        "z" => Role::Z,
        "r" | "red" => Role::R,
        "g" | "green" => Role::G,
        "b" | "blue" => Role::B,
        "nx" | "normal_x" => Role::Nx,
        "ny" | "normal_y" => Role::Ny,
        "nz" | "normal_z" => Role::Nz,
        "i" | "intensity" | "scalar_intensity" => Role::Intensity,
        "class" | "classification" | "scalar_classification" => Role::Class,
        _ => return None,
    })
}

fn is_comment(line: &[u8]) -> bool {
    let t = line.trim_ascii_start();
    t.starts_with(b"#") || t.starts_with(b"//") || t.starts_with(b"%")
}

/// The column names of a header line (comment markers removed).
fn header_names(line: &[u8]) -> Vec<String> {
    let t = line.trim_ascii_start();
    let t = t
        .strip_prefix(b"//")
        .or_else(|| t.strip_prefix(b"#"))
        .or_else(|| t.strip_prefix(b"%"))
        .unwrap_or(t);
    Tokens::with_commas(t)
        .map(|tok| String::from_utf8_lossy(tok).trim().to_string())
        .collect()
}

fn roles_by_name(names: &[String]) -> Vec<Option<Role>> {
    let mut seen = Vec::new();
    names
        .iter()
        .map(|n| {
            let r = role_of(n).filter(|r| !seen.contains(r));
            if let Some(r) = r {
                seen.push(r);
            }
            r
        })
        .collect()
}

fn roles_by_count(n: usize) -> Vec<Option<Role>> {
    use Role::*;
    let head: &[Role] = match n {
        4 => &[X, Y, Z, Intensity],
        6 => &[X, Y, Z, R, G, B],
        7 => &[X, Y, Z, Intensity, R, G, B],
        _ => &[X, Y, Z],
    };
    let mut roles: Vec<Option<Role>> = head.iter().copied().map(Some).collect();
    roles.resize(n.max(roles.len()), None);
    roles
}

/// Parse a text point list held in memory.
pub fn read_bytes(bytes: &[u8]) -> Result<PointCloud, ParseError> {
    let mut pos = 0usize;
    let mut line_no = 0u64;
    let mut names: Option<Vec<String>> = None;
    let mut count_line: Option<(u64, u64)> = None;
    // Find the first point line, reading a header or count line before it.
    let (start, first_line, ncols) = loop {
        let rest = bytes.get(pos..).unwrap_or_default();
        if rest.is_empty() {
            return Err(ParseError::new(
                Location::Line(line_no.max(1)),
                "no points: the file holds no point line",
            ));
        }
        let end = rest.iter().position(|&b| b == b'\n');
        let line = rest.get(..end.unwrap_or(rest.len())).unwrap_or_default();
        line_no += 1;
        let line_start = pos;
        pos += line.len() + usize::from(end.is_some());
        if is_blank(line) {
            continue;
        }
        if is_comment(line) {
            let n = header_names(line);
            let roles = roles_by_name(&n);
            if names.is_none()
                && [Role::X, Role::Y, Role::Z]
                    .iter()
                    .all(|r| roles.contains(&Some(*r)))
            {
                names = Some(n);
            }
            continue;
        }
        let toks: Vec<&[u8]> = Tokens::with_commas(line).collect();
        let first = toks.first().copied().unwrap_or_default();
        if parse_f64(first).is_none() {
            if names.is_some() {
                return Err(ParseError::new(
                    Location::Line(line_no),
                    format!("invalid number `{}`", show(first)),
                ));
            }
            names = Some(header_names(line));
            continue;
        }
        if toks.len() == 1 && count_line.is_none() && first.iter().all(u8::is_ascii_digit) {
            let n = std::str::from_utf8(first)
                .ok()
                .and_then(|t| t.parse::<u64>().ok())
                .ok_or_else(|| {
                    ParseError::new(Location::Line(line_no), "point count out of range")
                })?;
            count_line = Some((n, line_no));
            continue;
        }
        if toks.len() < 3 {
            return Err(ParseError::new(
                Location::Line(line_no),
                format!("expected at least 3 values, found {}", toks.len()),
            ));
        }
        break (line_start, line_no, toks.len());
    };
    let mut roles = match &names {
        Some(n) => {
            let mut r = roles_by_name(n);
            r.resize(ncols, None);
            r.truncate(ncols);
            if ![Role::X, Role::Y, Role::Z]
                .iter()
                .all(|x| r.contains(&Some(*x)))
            {
                // Unnamed positions: the first three columns.
                r = r
                    .into_iter()
                    .map(|v| v.filter(|x| !matches!(x, Role::X | Role::Y | Role::Z)))
                    .collect();
                for (k, axis) in [Role::X, Role::Y, Role::Z].into_iter().enumerate() {
                    if let Some(slot) = r.get_mut(k) {
                        *slot = Some(axis);
                    }
                }
            }
            r
        }
        None => roles_by_count(ncols),
    };
    // Keep colour/normal triples only when complete.
    for group in [[Role::R, Role::G, Role::B], [Role::Nx, Role::Ny, Role::Nz]] {
        if !group.iter().all(|g| roles.contains(&Some(*g))) {
            for r in roles.iter_mut() {
                if r.is_some_and(|x| group.contains(&x)) {
                    *r = None;
                }
            }
        }
    }
    let has = Has {
        colors: roles.contains(&Some(Role::R)),
        intensity: roles.contains(&Some(Role::Intensity)),
        normals: roles.contains(&Some(Role::Nx)),
        class: roles.contains(&Some(Role::Class)),
    };
    let text = bytes.get(start..).unwrap_or_default();
    let parse = |line: &[u8], no: u64, cols: &mut Columns| -> Result<(), ParseError> {
        if is_blank(line) || is_comment(line) {
            return Ok(());
        }
        let mut r = Record::default();
        let mut found = 0usize;
        let mut toks = Tokens::with_commas(line);
        loop {
            let Some(Some(role)) = roles.get(found) else {
                if toks.next().is_none() {
                    break;
                }
                found += 1;
                continue;
            };
            let Some(v) = toks.next_f64() else {
                break;
            };
            let v = v.map_err(|tok| {
                ParseError::new(
                    Location::Line(no),
                    format!("invalid number `{}` in column {}", show(tok), found + 1),
                )
            })?;
            set_role(&mut r, *role, Kind::U8, v);
            found += 1;
        }
        if found != ncols {
            return Err(io::count_error(no, ncols, found));
        }
        cols.push(&r);
        Ok(())
    };
    let cols = io::parse_lines(text, first_line, has, usize::MAX, parse)?;
    let cloud = cols.into_cloud(None);
    if let Some((n, line)) = count_line
        && cloud.len() as u64 != n
    {
        return Err(ParseError::new(
            Location::Line(line),
            format!(
                "the count line says {n} points, the file holds {}",
                cloud.len()
            ),
        ));
    }
    Ok(cloud)
}

/// Write `cloud` as text: `x y z` or `x y z r g b` per line, values
/// separated by `separator` (`' '` or `','`). A cloud whose attributes do
/// not have one entry per point is an `InvalidInput` error.
pub fn write<W: Write + ?Sized>(
    w: &mut W,
    cloud: &PointCloud,
    precision: Precision,
    separator: char,
) -> std::io::Result<()> {
    io::check_cloud(cloud)?;
    let mut sep = [0u8; 4];
    let sep = separator.encode_utf8(&mut sep).as_bytes();
    let encode = |range: std::ops::Range<usize>, buf: &mut Vec<u8>| {
        for i in range {
            let p = cloud.positions.get(i).copied().unwrap_or_default();
            for (k, v) in p.into_iter().enumerate() {
                if k > 0 {
                    buf.extend_from_slice(sep);
                }
                io::push_coord(buf, v, precision);
            }
            if let Some(c) = cloud.colors.as_ref().and_then(|c| c.get(i)) {
                for v in c {
                    buf.extend_from_slice(sep);
                    io::push_display(buf, PointCloud::color16_to_8(*v));
                }
            }
            buf.push(b'\n');
        }
    };
    io::write_chunked(w, cloud.len(), io::POINT_CHUNK, encode)
}

#[cfg(test)]
mod tests {
    use super::super::io::testutil::*;
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn layouts() {
        let c = read_bytes(b"# a comment\n1 2 3\n\n4 5 6\r\n").unwrap();
        assert_eq!(c.positions, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
        assert!(c.colors.is_none() && c.intensity.is_none());
        let c = read_bytes(b"1,2,3,255,0,1\n4,5,6,0,128,2\n").unwrap();
        assert_eq!(
            c.colors.unwrap(),
            vec![[65535, 0, 257], [0, 128 * 257, 514]]
        );
        let c = read_bytes(b"2\n1 2 3 -7 255 0 1\n4 5 6 9 0 128 2\n").unwrap();
        assert_eq!(c.intensity.unwrap(), vec![-7.0, 9.0]);
        assert_eq!(c.colors.unwrap()[1], [0, 128 * 257, 514]);
        let c = read_bytes(b"1 2 3 0.5\n").unwrap();
        assert_eq!(c.intensity.unwrap(), vec![0.5]);
        let c = read_bytes(b"1 2 3 4 5\n").unwrap();
        assert!(c.intensity.is_none() && c.colors.is_none());
        let c = read_bytes(b"Z;Y;X;Classification\n3;2;1;6\n").unwrap();
        assert_eq!(c.positions, vec![[1.0, 2.0, 3.0]]);
        assert_eq!(c.classification.unwrap(), vec![6]);
        let c = read_bytes(b"//X,Y,Z,R,G,B,Nx,Ny,Nz\n1,2,3,4,5,6,0,0,1\n").unwrap();
        assert_eq!(c.colors.unwrap(), vec![[4 * 257, 5 * 257, 6 * 257]]);
        assert_eq!(c.normals.unwrap(), vec![[0.0, 0.0, 1.0]]);
        let c = read_bytes(b"easting northing height red\n1 2 3 4\n").unwrap();
        assert_eq!(c.positions, vec![[1.0, 2.0, 3.0]]);
        assert!(c.colors.is_none());
        // No point line: an error, as an empty file is in every format.
        for empty in [&b""[..], b"# only comments\n\n", b"42\n", b"x y z\n"] {
            let e = read_bytes(empty).unwrap_err().to_string();
            assert!(e.contains("no points"), "{e}");
        }
        // A .pts count must match the points.
        assert_eq!(read_bytes(b"2\n1 2 3\n4 5 6\n").unwrap().len(), 2);
        let e = read_bytes(b"3\n1 2 3\n4 5 6\n").unwrap_err().to_string();
        assert!(e.contains("says 3 points") && e.contains("holds 2"), "{e}");
    }

    #[test]
    fn errors() {
        let e = read_bytes(b"1 2 3 4 5 6\n1 2 3 4 5 6\n\n# c\n1 2 3 4\n").unwrap_err();
        assert_eq!(e.to_string(), "line 5: expected 6 values, found 4");
        let e = read_bytes(b"1 2 3\n1 2 x\n").unwrap_err();
        assert_eq!(e.to_string(), "line 2: invalid number `x` in column 3");
        let e = read_bytes(b"1 2\n").unwrap_err();
        assert_eq!(e.to_string(), "line 1: expected at least 3 values, found 2");
        let e = read_bytes(b"x y z\nfoo 1 2\n").unwrap_err();
        assert_eq!(e.to_string(), "line 2: invalid number `foo`");
    }

    #[test]
    fn writes_shortest_round_trip() {
        let cloud = PointCloud {
            positions: vec![[0.1, -2.0, 1e-300], [123456.789, 1.0 / 3.0, 5e20]],
            colors: Some(vec![[65535, 0, 300], [257, 514, 771]]),
            ..PointCloud::default()
        };
        let mut out = Vec::new();
        write(&mut out, &cloud, Precision::F64, ' ').unwrap();
        assert_eq!(
            String::from_utf8(out.clone()).unwrap(),
            "0.1 -2 1e-300 255 0 1\n123456.789 0.3333333333333333 5e20 1 2 3\n"
        );
        let back = read_bytes(&out).unwrap();
        assert_eq!(back, colors_8bit(cloud.clone()));
        let mut out = Vec::new();
        write(&mut out, &cloud, Precision::F32, ',').unwrap();
        assert!(
            String::from_utf8(out.clone())
                .unwrap()
                .starts_with("0.1,-2,0,255,0,1\n123456.79,")
        );
    }

    proptest! {
        #![proptest_config(config(256))]
        #[test]
        fn round_trips(cloud in cloud(40), comma in any::<bool>()) {
            let sep = if comma { ',' } else { ' ' };
            let mut want = colors_8bit(cloud.clone());
            want.intensity = None;
            want.normals = None;
            want.classification = None;
            let mut out = Vec::new();
            write(&mut out, &cloud, Precision::F64, sep).unwrap();
            if cloud.is_empty() {
                // An empty list is not a readable file.
                prop_assert!(read_bytes(&out).is_err());
            } else {
                let back = read_bytes(&out).unwrap();
                prop_assert_eq!(&back, &want);
                let mut out = Vec::new();
                write(&mut out, &cloud, Precision::F32, sep).unwrap();
                let back = read_bytes(&out).unwrap();
                prop_assert_eq!(positions_f32(&back), positions_f32(&cloud));
            }
        }
    }

    proptest! {
        #![proptest_config(fuzz_config())]
        #[test]
        fn fuzz_xyz_no_panic(
            cloud in cloud(12),
            muts in prop::collection::vec(mutation(), 1..6),
            random in prop::collection::vec(any::<u8>(), 0..256),
        ) {
            let mut out = b"x y z r g b\n".to_vec();
            write(&mut out, &cloud, Precision::F64, ' ').unwrap();
            let hl = out.len();
            let _ = read_bytes(&mutate(out, hl, &muts));
            let _ = read_bytes(&random);
        }
    }
}

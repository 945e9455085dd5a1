//! World files (`.wld`, `.tfw`, `.jgw`, `.pgw`, `.tifw`, ...): the six-line
//! affine georeference that sits next to an image, and `.prj` sidecars with
//! the image's CRS as WKT.
//!
//! A world file holds, one per line, `A D B E C F` where
//! `x = A*col + B*row + C`, `y = D*col + E*row + F` maps the **centre** of
//! pixel `(col, row)` (0-based) to map coordinates. [`GeoTransform`] is
//! corner-based (see [`crate::raster`]), so reading shifts the origin by half
//! a pixel: `x0 = C - A/2 - B/2`, `y0 = F - D/2 - E/2`; writing shifts back.

use super::GeoTransform;
use crate::{Error, Location, ParseError, Result};
use skyloc_core::crs::Crs;
use skyloc_core::fsutil;
use std::path::{Path, PathBuf};

/// Number of values in a world file.
const WORLD_FILE_VALUES: usize = 6;

/// Largest world file accepted (a real one is about 100 bytes).
const MAX_WORLD_FILE_BYTES: usize = 64 * 1024;

/// Parse the text of a world file into a corner-based [`GeoTransform`].
///
/// Exactly six numbers are required, one per line; blank lines and
/// surrounding white space are ignored. Errors give the 1-based line.
pub fn parse_world_file(text: &str) -> std::result::Result<GeoTransform, ParseError> {
    if text.len() > MAX_WORLD_FILE_BYTES {
        return Err(ParseError::new(
            Location::File,
            format!("{} bytes is too long for a world file", text.len()),
        ));
    }
    let mut values = [0.0f64; WORLD_FILE_VALUES];
    let mut count = 0usize;
    let mut last_line = 0u64;
    for (index, line) in text.lines().enumerate() {
        let line_no = index as u64 + 1;
        last_line = line_no;
        let field = line.trim().trim_start_matches('\u{feff}');
        if field.is_empty() {
            continue;
        }
        let Some(slot) = values.get_mut(count) else {
            return Err(ParseError::new(
                Location::Line(line_no),
                format!("more than {WORLD_FILE_VALUES} values in a world file"),
            ));
        };
        let value: f64 = field.parse().map_err(|_| {
            ParseError::new(
                Location::Line(line_no),
                format!("not a number: '{}'", truncate(field)),
            )
        })?;
        if !value.is_finite() {
            return Err(ParseError::new(
                Location::Line(line_no),
                format!("value is not finite: '{}'", truncate(field)),
            ));
        }
        *slot = value;
        count += 1;
    }
    if count < WORLD_FILE_VALUES {
        return Err(ParseError::new(
            Location::Line(last_line.max(1)),
            format!("a world file needs {WORLD_FILE_VALUES} values, found {count}"),
        ));
    }
    let [a, d, b, e, c, f] = values;
    let geo = GeoTransform {
        coeffs: [c - a / 2.0 - b / 2.0, a, b, f - d / 2.0 - e / 2.0, d, e],
    };
    let det = a * e - b * d;
    if det == 0.0 || !det.is_finite() {
        return Err(ParseError::new(
            Location::File,
            "world file transform is degenerate (zero pixel size)",
        ));
    }
    Ok(geo)
}

/// The text of a world file for `geo` (six lines, pixel-centre origin,
/// shortest round-trip decimal representation, so parsing gives back the
/// same numbers up to the half-pixel shift's rounding).
pub fn format_world_file(geo: &GeoTransform) -> String {
    let [x0, a, b, y0, d, e] = geo.coeffs;
    let c = x0 + a / 2.0 + b / 2.0;
    let f = y0 + d / 2.0 + e / 2.0;
    format!("{a}\n{d}\n{b}\n{e}\n{c}\n{f}\n")
}

/// Read a world file.
pub fn read_world_file(path: &Path) -> Result<GeoTransform> {
    let bytes = fsutil::read_file(path)?;
    let text = std::str::from_utf8(&bytes).map_err(|e| {
        Error::parse(
            path,
            Location::Byte(e.valid_up_to() as u64),
            "world file is not valid UTF-8 text",
        )
    })?;
    parse_world_file(text).map_err(|e| e.in_file(path))
}

/// Write a world file atomically.
pub fn write_world_file(path: &Path, geo: &GeoTransform) -> Result<()> {
    fsutil::write_bytes_atomic(path, format_world_file(geo).as_bytes())
}

/// Sidecar extensions tried for an image, in order: the format's
/// three-letter convention (first and last letter of the extension + `w`:
/// `tif` -> `tfw`, `jpg` -> `jgw`, `png` -> `pgw`), the extension + `w`
/// (`tifw`, `jpgw`), then `wld`.
pub fn world_file_extensions(image: &Path) -> Vec<String> {
    let ext = fsutil::extension_lower(image);
    let mut out = Vec::new();
    let chars: Vec<char> = ext.chars().collect();
    if let (Some(first), Some(last)) = (chars.first(), chars.last())
        && chars.len() >= 2
    {
        out.push(format!("{first}{last}w"));
    }
    if !ext.is_empty() {
        out.push(format!("{ext}w"));
    }
    out.push("wld".to_string());
    out.dedup();
    out
}

/// The world file next to `image`, if there is one (extensions as in
/// [`world_file_extensions`], matched case-insensitively).
pub fn find_world_file(image: &Path) -> Option<PathBuf> {
    world_file_extensions(image)
        .iter()
        .find_map(|ext| find_sidecar(image, ext))
}

/// The `.prj` file next to `image` (same stem), if there is one.
pub fn find_prj(image: &Path) -> Option<PathBuf> {
    find_sidecar(image, "prj")
}

/// Read a `.prj` sidecar (WKT) as a [`Crs`].
pub fn read_prj(path: &Path) -> Result<Crs> {
    let text = fsutil::read_text(path)?;
    let text = text.trim_start_matches('\u{feff}').trim();
    if text.is_empty() {
        return Err(Error::parse(path, Location::File, "empty .prj file"));
    }
    Ok(Crs::from_wkt(text))
}

/// `image` with extension `ext` when that file exists, trying the exact
/// case, upper case, then any case (by listing the folder).
fn find_sidecar(image: &Path, ext: &str) -> Option<PathBuf> {
    let stem = image.file_stem()?.to_string_lossy().into_owned();
    for candidate in [ext.to_ascii_lowercase(), ext.to_ascii_uppercase()] {
        let path = image.with_file_name(format!("{stem}.{candidate}"));
        if path.is_file() {
            return Some(path);
        }
    }
    let wanted = format!("{stem}.{ext}").to_lowercase();
    let dir = match image.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let mut matches: Vec<PathBuf> = std::fs::read_dir(&dir)
        .ok()?
        .filter_map(|entry| entry.ok())
        .filter(|entry| entry.file_name().to_string_lossy().to_lowercase() == wanted)
        .map(|entry| image.with_file_name(entry.file_name()))
        .filter(|p| p.is_file())
        .collect();
    matches.sort();
    matches.into_iter().next()
}

fn truncate(s: &str) -> String {
    const SHOWN: usize = 40;
    s.chars().take(SHOWN).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use skyloc_core::testing::shared_data;

    use skyloc_core::testing::fuzz_cases;

    #[test]
    fn centre_to_corner() {
        let geo = parse_world_file("2.0\n0.0\n0.0\n-3.0\n101.0\n199.5\n").unwrap();
        assert_eq!(geo.coeffs, [100.0, 2.0, 0.0, 201.0, 0.0, -3.0]);
        // The centre of pixel (0, 0) is the world file's (C, F).
        assert_eq!(geo.pixel_to_map(0.5, 0.5), [101.0, 199.5]);
        let rotated = parse_world_file("1\n0.5\n0.25\n-1\n10\n20").unwrap();
        assert_eq!(
            rotated.coeffs,
            [10.0 - 0.5 - 0.125, 1.0, 0.25, 20.0 - 0.25 + 0.5, 0.5, -1.0]
        );
        assert_eq!(rotated.pixel_to_map(0.5, 0.5), [10.0, 20.0]);
    }

    #[test]
    fn format_round_trip() {
        let geo = GeoTransform::north_up(635615.4278659122, 853362.6430851521, 1.0, 1.0);
        let back = parse_world_file(&format_world_file(&geo)).unwrap();
        assert_eq!(back, geo);
        let odd = GeoTransform {
            coeffs: [
                576668.3651221254,
                0.4337494238428024,
                0.01,
                5188205.85293994,
                -0.02,
                -0.4128808660854428,
            ],
        };
        let back = parse_world_file(&format_world_file(&odd)).unwrap();
        for (a, b) in back.coeffs.iter().zip(odd.coeffs) {
            assert!((a - b).abs() <= 1e-9 * b.abs().max(1.0), "{a} vs {b}");
        }
    }

    #[test]
    fn errors_name_lines() {
        let e = parse_world_file("1\n0\nx\n-1\n0\n0\n").unwrap_err();
        assert_eq!(e.at, Location::Line(3));
        let e = parse_world_file("1\n0\n0\n-1\n0\n").unwrap_err();
        assert!(e.message.contains("found 5"), "{e}");
        let e = parse_world_file("1\n0\n0\n-1\n0\n0\n7\n").unwrap_err();
        assert_eq!(e.at, Location::Line(7));
        assert!(parse_world_file("0\n0\n0\n0\n1\n1\n").is_err());
        assert!(parse_world_file("1\n0\n0\nNaN\n1\n1\n").is_err());
        // Blank lines, CRLF and white space are fine.
        let geo = parse_world_file("\r\n 1 \r\n0\r\n\r\n0\r\n-1\r\n0.5\r\n-0.5\r\n\r\n").unwrap();
        assert_eq!(geo.coeffs, [0.0, 1.0, 0.0, 0.0, 0.0, -1.0]);
    }

    #[test]
    fn sidecar_search() {
        let dir = tempfile::tempdir().unwrap();
        let img = dir.path().join("photo.JPG");
        std::fs::write(&img, b"x").unwrap();
        assert_eq!(find_world_file(&img), None);
        assert_eq!(world_file_extensions(&img), ["jgw", "jpgw", "wld"]);
        let wld = dir.path().join("photo.wld");
        std::fs::write(&wld, "1\n0\n0\n-1\n0.5\n-0.5\n").unwrap();
        assert_eq!(find_world_file(&img), Some(wld.clone()));
        // The format-specific name wins over .wld, in any case.
        let jgw = dir.path().join("photo.JgW");
        std::fs::write(&jgw, "2\n0\n0\n-2\n1\n-1\n").unwrap();
        assert_eq!(find_world_file(&img), Some(jgw.clone()));
        assert_eq!(
            read_world_file(&jgw).unwrap().coeffs,
            [0.0, 2.0, 0.0, 0.0, 0.0, -2.0]
        );
        let tif = dir.path().join("a.tiff");
        assert_eq!(world_file_extensions(&tif), ["tfw", "tiffw", "wld"]);
        // .prj
        assert_eq!(find_prj(&img), None);
        let prj = dir.path().join("photo.PRJ");
        std::fs::write(&prj, r#"GEOGCS["WGS 84",AUTHORITY["EPSG","4326"]]"#).unwrap();
        assert_eq!(find_prj(&img), Some(prj.clone()));
        assert_eq!(read_prj(&prj).unwrap().epsg, Some(4326));
        // write + read
        let out = dir.path().join("out.tfw");
        let geo = GeoTransform::north_up(10.0, 20.0, 0.5, 0.25);
        write_world_file(&out, &geo).unwrap();
        assert_eq!(read_world_file(&out).unwrap(), geo);
        let bad = dir.path().join("bad.wld");
        std::fs::write(&bad, "1\n2\n").unwrap();
        let e = read_world_file(&bad).unwrap_err().to_string();
        assert!(e.contains("bad.wld") && e.contains("line 2"), "{e}");
    }

    #[test]
    fn autzen_world_file() {
        let Some(jpg) = shared_data("autzen/autzen.jpg") else {
            return;
        };
        let wld = find_world_file(&jpg).unwrap();
        assert_eq!(wld.file_name().unwrap(), "autzen.wld");
        let geo = read_world_file(&wld).unwrap();
        // C, F = 635615.9278659122, 853362.1430851521 at the centre of the
        // top-left pixel; 1 ft pixels.
        assert_eq!(
            geo.coeffs,
            [
                635615.9278659122 - 0.5,
                1.0,
                0.0,
                853362.1430851521 + 0.5,
                0.0,
                -1.0
            ]
        );
        assert_eq!(find_prj(&jpg), None);
    }

    fn mutate(base: &[u8], ops: &[(u8, usize, u8)]) -> Vec<u8> {
        let mut v = base.to_vec();
        for &(kind, pos, byte) in ops {
            let len = v.len();
            match kind % 5 {
                0 if len > 0 => v[pos % len] ^= 1 << (byte % 8),
                1 if len > 0 => v[pos % len] = byte,
                2 => v.truncate(pos % (len + 1)),
                3 => v.insert(pos % (len + 1), byte),
                _ if len > 0 => {
                    // Edit a number: overwrite a digit with another character
                    // of the number alphabet.
                    const ALPHABET: &[u8] = b"0123456789.-+eE \n\r";
                    v[pos % len] = ALPHABET[byte as usize % ALPHABET.len()];
                }
                _ => {}
            }
        }
        v
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: fuzz_cases(), ..ProptestConfig::default() })]

        #[test]
        fn fuzz_worldfile_no_panic(
            ops in prop::collection::vec((any::<u8>(), any::<usize>(), any::<u8>()), 0..8),
            random in prop::collection::vec(any::<u8>(), 0..200),
            use_random in any::<bool>(),
        ) {
            const VALID: &[u8] = b"1.0000000000\n0.0000000000\n0.0000000000\n-1.0000000000\n635615.9278659122\n853362.1430851521\n";
            let bytes = if use_random { random } else { mutate(VALID, &ops) };
            let text = String::from_utf8_lossy(&bytes);
            let _ = parse_world_file(&text);
        }
    }
}

//! Drone photo metadata: EXIF (GPS, time, focal length, camera) and the DJI
//! `drone-dji:` XMP attitude tags, read without decoding the pixels.

use crate::{Error, Result};
use exif::{In, Tag, Value};
use skyloc_core::pose::EulerConvention;
use std::path::{Path, PathBuf};

/// The APP1 signature of an XMP packet inside a JPEG.
const XMP_SIGNATURE: &[u8] = b"http://ns.adobe.com/xap/1.0/\0";
/// The DJI XMP namespace URI.
const DJI_NAMESPACE: &str = "http://www.dji.com/drone-dji/1.0/";
/// The usual prefix bound to [`DJI_NAMESPACE`].
const DJI_DEFAULT_PREFIX: &str = "drone-dji";
/// Width of a 35 mm film frame, mm: OpenSfM's normalised focal length is
/// `FocalLengthIn35mmFilm / 36` (focal over the larger sensor side).
const FILM_35MM_WIDTH_MM: f64 = 36.0;
/// Seconds per day.
const SECONDS_PER_DAY: f64 = 86_400.0;

/// The DJI `drone-dji:` XMP tags (degrees, metres); `None` when absent or
/// not a finite number.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DjiXmp {
    /// `GimbalYawDegree`: camera heading, clockwise from north.
    pub gimbal_yaw_deg: Option<f64>,
    /// `GimbalPitchDegree`: camera elevation, −90 = nadir.
    pub gimbal_pitch_deg: Option<f64>,
    /// `GimbalRollDegree`.
    pub gimbal_roll_deg: Option<f64>,
    /// `FlightYawDegree`: aircraft heading.
    pub flight_yaw_deg: Option<f64>,
    /// `FlightPitchDegree`.
    pub flight_pitch_deg: Option<f64>,
    /// `FlightRollDegree`.
    pub flight_roll_deg: Option<f64>,
    /// `RelativeAltitude`: height above the take-off point, metres.
    pub relative_altitude_m: Option<f64>,
    /// `AbsoluteAltitude`: altitude as the drone reports it, metres.
    pub absolute_altitude_m: Option<f64>,
}

impl DjiXmp {
    /// The gimbal attitude as a [`EulerConvention::YawPitchRoll`] (roll 0
    /// when absent); `None` without yaw and pitch.
    pub fn gimbal_angles(&self) -> Option<EulerConvention> {
        Some(EulerConvention::YawPitchRoll {
            yaw: self.gimbal_yaw_deg?,
            pitch: self.gimbal_pitch_deg?,
            roll: self.gimbal_roll_deg.unwrap_or(0.0),
        })
    }
}

/// What a drone photo says about itself.
#[derive(Debug, Clone, PartialEq)]
pub struct PhotoMeta {
    /// The file.
    pub path: PathBuf,
    /// Width of the stored JPEG in pixels (from its frame header, which may
    /// differ from the EXIF dimensions of a downscaled copy).
    pub width: u32,
    /// Height of the stored JPEG in pixels.
    pub height: u32,
    /// EXIF `PixelXDimension`, when present (the original width).
    pub exif_width: Option<u32>,
    /// EXIF `PixelYDimension`, when present.
    pub exif_height: Option<u32>,
    /// EXIF `Make`.
    pub make: Option<String>,
    /// EXIF `Model`.
    pub model: Option<String>,
    /// EXIF `DateTimeOriginal` as written (`YYYY:MM:DD HH:MM:SS`, camera
    /// clock, no time zone).
    pub datetime_original: Option<String>,
    /// `DateTimeOriginal` in seconds since 1970-01-01 00:00 of the camera
    /// clock (differences are meaningful, the absolute value is not UTC).
    pub timestamp_s: Option<f64>,
    /// GPS latitude, degrees (south negative).
    pub lat_deg: f64,
    /// GPS longitude, degrees (west negative).
    pub lon_deg: f64,
    /// GPS altitude, metres (negative below sea level).
    pub gps_altitude_m: Option<f64>,
    /// EXIF `FocalLength`, mm.
    pub focal_length_mm: Option<f64>,
    /// EXIF `FocalLengthIn35mmFilm`, mm.
    pub focal_length_35mm: Option<f64>,
    /// The DJI XMP tags.
    pub dji: DjiXmp,
}

impl PhotoMeta {
    /// The camera altitude: XMP `AbsoluteAltitude`, else the GPS altitude.
    pub fn altitude_m(&self) -> Option<f64> {
        self.dji.absolute_altitude_m.or(self.gps_altitude_m)
    }

    /// OpenSfM's normalised focal length (focal / larger image side) from
    /// `FocalLengthIn35mmFilm / 36`.
    pub fn normalised_focal(&self) -> Option<f64> {
        self.focal_length_35mm
            .filter(|f| *f > 0.0)
            .map(|f| f / FILM_35MM_WIDTH_MM)
    }

    /// `"make model"` (lower case), or `"camera"` when neither is known.
    pub fn camera_id(&self) -> String {
        let id = [self.make.as_deref(), self.model.as_deref()]
            .into_iter()
            .flatten()
            .collect::<Vec<_>>()
            .join(" ")
            .to_lowercase();
        if id.is_empty() { "camera".into() } else { id }
    }
}

/// Reads the EXIF and XMP metadata of a JPEG drone photo. Errors name the
/// file: not a JPEG, no frame header, no EXIF, no GPS position.
pub fn read_photo_meta(path: &Path) -> Result<PhotoMeta> {
    let bytes = skyloc_core::fsutil::read_file(path)?;
    photo_meta_from_bytes(path, &bytes)
}

/// [`read_photo_meta`] on bytes already read (`path` names them in errors).
pub fn photo_meta_from_bytes(path: &Path, bytes: &[u8]) -> Result<PhotoMeta> {
    let bad = |m: &str| Error::input(path, m.to_string());
    let segments = scan_jpeg(bytes).map_err(|m| bad(&m))?;
    let (width, height) = segments
        .size
        .ok_or_else(|| bad("JPEG has no frame header (SOF) before the scan"))?;
    let exif = exif::Reader::new()
        .read_from_container(&mut std::io::Cursor::new(bytes))
        .map_err(|e| bad(&format!("no EXIF metadata ({e})")))?;
    let lat = gps_coordinate(&exif, Tag::GPSLatitude, Tag::GPSLatitudeRef, b'S');
    let lon = gps_coordinate(&exif, Tag::GPSLongitude, Tag::GPSLongitudeRef, b'W');
    let (Some(lat_deg), Some(lon_deg)) = (lat, lon) else {
        return Err(bad("EXIF has no GPS latitude/longitude"));
    };
    if !(lat_deg.abs() <= 90.0 && lon_deg.abs() <= 360.0) {
        return Err(bad(&format!(
            "EXIF GPS position out of range: lat {lat_deg}, lon {lon_deg}"
        )));
    }
    let gps_altitude_m = first_number(&exif, Tag::GPSAltitude).map(|a| {
        let below = matches!(
            exif.get_field(Tag::GPSAltitudeRef, In::PRIMARY).map(|f| &f.value),
            Some(Value::Byte(v)) if v.first() == Some(&1)
        );
        if below { -a } else { a }
    });
    let datetime_original = ascii(&exif, Tag::DateTimeOriginal);
    let timestamp_s = datetime_original.as_deref().and_then(parse_exif_datetime);
    let dji = segments
        .xmp
        .map(|x| parse_dji_xmp(&String::from_utf8_lossy(x)))
        .unwrap_or_default();
    Ok(PhotoMeta {
        path: path.to_path_buf(),
        width,
        height,
        exif_width: first_number(&exif, Tag::PixelXDimension).map(|v| v as u32),
        exif_height: first_number(&exif, Tag::PixelYDimension).map(|v| v as u32),
        make: ascii(&exif, Tag::Make),
        model: ascii(&exif, Tag::Model),
        datetime_original,
        timestamp_s,
        lat_deg,
        lon_deg,
        gps_altitude_m,
        focal_length_mm: first_number(&exif, Tag::FocalLength),
        focal_length_35mm: first_number(&exif, Tag::FocalLengthIn35mmFilm),
        dji,
    })
}

/// What [`scan_jpeg`] finds.
struct JpegSegments<'a> {
    /// `(width, height)` from the first SOF marker.
    size: Option<(u32, u32)>,
    /// The XMP packet (after the APP1 signature).
    xmp: Option<&'a [u8]>,
}

/// Walks the JPEG marker segments up to the first scan.
fn scan_jpeg(bytes: &[u8]) -> std::result::Result<JpegSegments<'_>, String> {
    if bytes.get(..2) != Some(&[0xFF, 0xD8]) {
        return Err("not a JPEG file (no SOI marker)".into());
    }
    let mut out = JpegSegments {
        size: None,
        xmp: None,
    };
    let mut pos = 2usize;
    loop {
        // Markers may be preceded by fill bytes 0xFF.
        if bytes.get(pos) != Some(&0xFF) {
            return Err(format!("corrupt JPEG: no marker at byte {pos}"));
        }
        while bytes.get(pos) == Some(&0xFF) {
            pos += 1;
        }
        let Some(&marker) = bytes.get(pos) else {
            return Err("truncated JPEG: ends inside a marker".into());
        };
        pos += 1;
        match marker {
            0xD9 | 0xDA => break,
            0x01 | 0xD0..=0xD7 => continue,
            _ => {}
        }
        let len = match bytes.get(pos..pos + 2) {
            Some(b) => usize::from(u16::from_be_bytes([b[0], b[1]])),
            None => return Err(format!("truncated JPEG: segment length at byte {pos}")),
        };
        if len < 2 {
            return Err(format!("corrupt JPEG: segment length {len} at byte {pos}"));
        }
        let Some(data) = bytes.get(pos + 2..pos + len) else {
            return Err(format!(
                "truncated JPEG: segment of {len} bytes at byte {pos} runs past the end"
            ));
        };
        let is_sof = matches!(marker, 0xC0..=0xCF) && !matches!(marker, 0xC4 | 0xC8 | 0xCC);
        if is_sof && out.size.is_none() && data.len() >= 5 {
            let h = u32::from(u16::from_be_bytes([data[1], data[2]]));
            let w = u32::from(u16::from_be_bytes([data[3], data[4]]));
            if w == 0 || h == 0 {
                return Err(format!("JPEG frame header gives a {w} x {h} image"));
            }
            out.size = Some((w, h));
        }
        if marker == 0xE1
            && out.xmp.is_none()
            && let Some(rest) = data.strip_prefix(XMP_SIGNATURE)
        {
            out.xmp = Some(rest);
        }
        pos += len;
    }
    Ok(out)
}

/// A GPS coordinate in degrees from its degrees/minutes/seconds rationals
/// and reference letter (`negative_ref` = `S` or `W`).
fn gps_coordinate(exif: &exif::Exif, tag: Tag, ref_tag: Tag, negative_ref: u8) -> Option<f64> {
    let field = exif.get_field(tag, In::PRIMARY)?;
    let parts: Vec<f64> = match &field.value {
        Value::Rational(v) => v.iter().map(|r| r.to_f64()).collect(),
        Value::SRational(v) => v.iter().map(|r| r.to_f64()).collect(),
        _ => return None,
    };
    let weights = [1.0, 1.0 / 60.0, 1.0 / 3600.0];
    if parts.is_empty() {
        return None;
    }
    let deg: f64 = parts.iter().zip(weights).map(|(p, w)| p * w).sum();
    if !deg.is_finite() {
        return None;
    }
    let negative = ascii(exif, ref_tag)
        .and_then(|s| s.trim().bytes().next())
        .is_some_and(|c| c.eq_ignore_ascii_case(&negative_ref));
    Some(if negative { -deg } else { deg })
}

/// The first value of a numeric EXIF field, finite.
fn first_number(exif: &exif::Exif, tag: Tag) -> Option<f64> {
    let field = exif.get_field(tag, In::PRIMARY)?;
    let v = match &field.value {
        Value::Rational(v) => v.first()?.to_f64(),
        Value::SRational(v) => v.first()?.to_f64(),
        Value::Short(v) => f64::from(*v.first()?),
        Value::Long(v) => f64::from(*v.first()?),
        Value::Byte(v) => f64::from(*v.first()?),
        Value::Float(v) => f64::from(*v.first()?),
        Value::Double(v) => *v.first()?,
        _ => return None,
    };
    v.is_finite().then_some(v)
}

/// An ASCII EXIF field, trimmed; `None` when absent or empty.
fn ascii(exif: &exif::Exif, tag: Tag) -> Option<String> {
    let field = exif.get_field(tag, In::PRIMARY)?;
    let Value::Ascii(v) = &field.value else {
        return None;
    };
    let s = String::from_utf8_lossy(v.first()?)
        .trim_matches(|c: char| c == '\0' || c.is_whitespace())
        .to_string();
    (!s.is_empty()).then_some(s)
}

/// `YYYY:MM:DD HH:MM:SS` (`-` also accepted in the date) to seconds since
/// 1970-01-01 of the same clock.
pub(crate) fn parse_exif_datetime(s: &str) -> Option<f64> {
    let s = s.trim();
    let (date, time) = s.split_once([' ', 'T'])?;
    let d: Vec<i64> = date
        .split([':', '-'])
        .map(|p| p.parse().ok())
        .collect::<Option<_>>()?;
    let t: Vec<f64> = time
        .split(':')
        .map(|p| p.parse().ok())
        .collect::<Option<_>>()?;
    let ([y, m, day], [hh, mm, ss]) = (d.as_slice(), t.as_slice()) else {
        return None;
    };
    if !(1..=12).contains(m) || !(1..=31).contains(day) {
        return None;
    }
    let days = days_from_civil(*y, *m, *day);
    Some(days as f64 * SECONDS_PER_DAY + hh * 3600.0 + mm * 60.0 + ss)
}

/// Days from 1970-01-01 of a proleptic Gregorian date (H. Hinnant).
fn days_from_civil(y: i64, m: i64, d: i64) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// The `drone-dji:` tags of an XMP packet, in attribute
/// (`drone-dji:GimbalYawDegree="+45.0"`) or element
/// (`<drone-dji:GimbalYawDegree>+45.0</drone-dji:GimbalYawDegree>`) form,
/// whatever prefix the packet binds to the DJI namespace.
pub fn parse_dji_xmp(xmp: &str) -> DjiXmp {
    let prefix = dji_prefix(xmp);
    let get = |name: &str| xmp_value(xmp, &format!("{prefix}:{name}"));
    DjiXmp {
        gimbal_yaw_deg: get("GimbalYawDegree"),
        gimbal_pitch_deg: get("GimbalPitchDegree"),
        gimbal_roll_deg: get("GimbalRollDegree"),
        flight_yaw_deg: get("FlightYawDegree"),
        flight_pitch_deg: get("FlightPitchDegree"),
        flight_roll_deg: get("FlightRollDegree"),
        relative_altitude_m: get("RelativeAltitude"),
        absolute_altitude_m: get("AbsoluteAltitude"),
    }
}

/// The prefix bound to the DJI namespace (`xmlns:PREFIX="...drone-dji/1.0/"`).
fn dji_prefix(xmp: &str) -> String {
    let mut rest = xmp;
    while let Some(i) = rest.find("xmlns:") {
        let after = &rest[i + "xmlns:".len()..];
        if let Some(eq) = after.find('=') {
            let name = after[..eq].trim();
            let value = after[eq + 1..].trim_start();
            let value = value.trim_start_matches(['"', '\'']);
            if value.starts_with(DJI_NAMESPACE) && !name.is_empty() {
                return name.to_string();
            }
        }
        rest = after;
    }
    DJI_DEFAULT_PREFIX.to_string()
}

/// The numeric value of qualified name `qname` in attribute or element form.
fn xmp_value(xmp: &str, qname: &str) -> Option<f64> {
    let mut start = 0;
    while let Some(i) = xmp[start..].find(qname) {
        let at = start + i;
        start = at + qname.len();
        let before = xmp[..at].chars().next_back();
        // The character after the name must end it (not a longer name).
        let after = &xmp[start..];
        let after_trim = after.trim_start();
        if before == Some('<') && after.starts_with('>') {
            let text = &after[1..];
            let end = text.find('<')?;
            return parse_number(&text[..end]);
        }
        if before.is_some_and(char::is_whitespace) && after_trim.starts_with('=') {
            let v = after_trim[1..].trim_start();
            let quote = v.chars().next()?;
            if quote != '"' && quote != '\'' {
                continue;
            }
            let body = &v[1..];
            let end = body.find(quote)?;
            return parse_number(&body[..end]);
        }
    }
    None
}

/// `"+12.3"`, `" -4 "` → a finite f64.
fn parse_number(s: &str) -> Option<f64> {
    let s = s.trim();
    let s = s.strip_prefix('+').unwrap_or(s);
    s.parse::<f64>().ok().filter(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xmp_attribute_and_element_forms() {
        let attr = r#"<rdf:Description xmlns:drone-dji="http://www.dji.com/drone-dji/1.0/"
            drone-dji:GimbalYawDegree="+45.00" drone-dji:GimbalPitchDegree='-89.9'
            drone-dji:RelativeAltitude="+39.80"/>"#;
        let x = parse_dji_xmp(attr);
        assert_eq!(x.gimbal_yaw_deg, Some(45.0));
        assert_eq!(x.gimbal_pitch_deg, Some(-89.9));
        assert_eq!(x.relative_altitude_m, Some(39.8));
        assert_eq!(x.gimbal_roll_deg, None);

        let elem = "<x xmlns:dji='http://www.dji.com/drone-dji/1.0/'>\
            <dji:FlightYawDegree> -12.5 </dji:FlightYawDegree>\
            <dji:AbsoluteAltitude>+198.31</dji:AbsoluteAltitude>\
            <dji:GimbalRollDegree>nan</dji:GimbalRollDegree></x>";
        let x = parse_dji_xmp(elem);
        assert_eq!(x.flight_yaw_deg, Some(-12.5));
        assert_eq!(x.absolute_altitude_m, Some(198.31));
        assert_eq!(x.gimbal_roll_deg, None, "NaN is rejected");
        assert!(
            parse_dji_xmp("garbage <<< drone-dji:GimbalYawDegree=")
                .gimbal_yaw_deg
                .is_none()
        );
    }

    #[test]
    fn exif_datetime() {
        let a = parse_exif_datetime("2016:06:23 10:00:00").unwrap();
        let b = parse_exif_datetime("2016:06:23 10:00:02.5").unwrap();
        assert!((b - a - 2.5).abs() < 1e-9);
        assert_eq!(parse_exif_datetime("1970:01:01 00:00:00"), Some(0.0));
        // 2000-03-01 is day 11017 since the epoch.
        assert_eq!(
            parse_exif_datetime("2000:03:01 00:00:00"),
            Some(11017.0 * SECONDS_PER_DAY)
        );
        assert_eq!(parse_exif_datetime("2016:13:01 00:00:00"), None);
        assert_eq!(parse_exif_datetime("junk"), None);
    }

    #[test]
    fn rejects_non_jpeg_and_truncated() {
        let p = Path::new("x.jpg");
        let e = photo_meta_from_bytes(p, b"\x89PNG....")
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.jpg") && e.contains("not a JPEG"), "{e}");
        let e = photo_meta_from_bytes(p, &[0xFF, 0xD8, 0xFF, 0xE1, 0x40, 0x00, 1, 2])
            .unwrap_err()
            .to_string();
        assert!(e.contains("truncated"), "{e}");
        assert!(photo_meta_from_bytes(p, &[]).is_err());
    }

    #[test]
    fn brighton_photo() {
        let Some(p) = skyloc_core::testing::shared_data("brighton/images/DJI_0018.JPG") else {
            return;
        };
        let m = read_photo_meta(&p).unwrap();
        assert_eq!((m.width, m.height), (1000, 562));
        assert_eq!(m.dji.gimbal_yaw_deg, Some(45.0));
        assert_eq!(m.dji.gimbal_pitch_deg, Some(-89.9));
        assert_eq!(m.dji.absolute_altitude_m, Some(198.31));
        assert_eq!(m.dji.relative_altitude_m, Some(39.8));
        assert!((m.lat_deg - 46.8426).abs() < 0.01, "{}", m.lat_deg);
        assert!((m.lon_deg + 91.994).abs() < 0.01, "{}", m.lon_deg);
        assert_eq!(m.camera_id(), "dji fc300s");
        let f = m.normalised_focal().unwrap();
        assert!((f - 0.5555).abs() < 1e-3, "{f}");
        assert!(m.timestamp_s.is_some(), "{:?}", m.datetime_original);
    }
}

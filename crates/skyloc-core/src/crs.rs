//! Coordinate reference systems as files carry them.
//!
//! skyloc does not reproject between arbitrary CRSs; it records what a file
//! says (an EPSG code and/or WKT) so that data can be matched and so that
//! UTM zones (EPSG 326xx / 327xx) can be used by [`crate::geodesy`].

use serde::{Deserialize, Serialize};
use std::fmt;

/// A coordinate reference system: an EPSG code, a WKT string, or both.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Crs {
    /// EPSG code, when known (e.g. 32615 for WGS 84 / UTM zone 15N).
    pub epsg: Option<u32>,
    /// OGC WKT (version 1 or 2) as found in the file, when present.
    pub wkt: Option<String>,
}

impl Crs {
    /// Whether `self` and `other` are the same CRS: by EPSG code when both
    /// have one, else by WKT text up to white space; `None` when it cannot
    /// be told (e.g. one has only a code, the other only WKT).
    pub fn same_as(&self, other: &Crs) -> Option<bool> {
        if let (Some(x), Some(y)) = (self.epsg, other.epsg) {
            return Some(x == y);
        }
        if let (Some(x), Some(y)) = (&self.wkt, &other.wkt) {
            let norm = |s: &str| s.split_whitespace().collect::<String>();
            return Some(norm(x) == norm(y));
        }
        None
    }

    /// A CRS known only by its EPSG code.
    pub fn from_epsg(code: u32) -> Self {
        Self {
            epsg: Some(code),
            wkt: None,
        }
    }

    /// A CRS known by its WKT; an EPSG code is taken from the outermost
    /// `AUTHORITY["EPSG","nnnn"]` / `ID["EPSG",nnnn]` when the WKT has one.
    pub fn from_wkt(wkt: impl Into<String>) -> Self {
        let wkt: String = wkt.into();
        let wkt = wkt.trim_end_matches('\0').trim().to_string();
        let epsg = epsg_from_wkt(&wkt);
        Self {
            epsg,
            wkt: Some(wkt),
        }
    }

    /// True when neither an EPSG code nor a WKT is known.
    pub fn is_empty(&self) -> bool {
        self.epsg.is_none() && self.wkt.as_deref().is_none_or(str::is_empty)
    }

    /// The UTM zone and hemisphere (`true` = north) when this is a WGS 84 /
    /// UTM CRS (EPSG 32601-32660 north, 32701-32760 south).
    pub fn utm_zone(&self) -> Option<(u8, bool)> {
        utm_zone_of_epsg(self.epsg?)
    }

    /// The name from the WKT (`PROJCS["name"...` or `PROJCRS["name"...`).
    pub fn name(&self) -> Option<&str> {
        let wkt = self.wkt.as_deref()?;
        let start = wkt.find('"')? + 1;
        let len = wkt[start..].find('"')?;
        Some(&wkt[start..start + len])
    }
}

/// UTM zone and hemisphere (`true` = north) of a WGS 84 / UTM EPSG code.
pub fn utm_zone_of_epsg(code: u32) -> Option<(u8, bool)> {
    const NORTH_BASE: u32 = 32600;
    const SOUTH_BASE: u32 = 32700;
    const ZONES: u32 = 60;
    match code {
        c if c > NORTH_BASE && c <= NORTH_BASE + ZONES => Some(((c - NORTH_BASE) as u8, true)),
        c if c > SOUTH_BASE && c <= SOUTH_BASE + ZONES => Some(((c - SOUTH_BASE) as u8, false)),
        _ => None,
    }
}

/// The EPSG code of the outermost object of a WKT string, if it names one.
///
/// WKT1 puts the object's `AUTHORITY` last, WKT2 its `ID` last, so the last
/// authority clause at bracket depth 1 is the one of the whole CRS.
fn epsg_from_wkt(wkt: &str) -> Option<u32> {
    let bytes = wkt.as_bytes();
    let mut depth = 0usize;
    let mut last: Option<u32> = None;
    let mut i = 0;
    while i < bytes.len() {
        match bytes[i] {
            b'[' | b'(' => depth += 1,
            b']' | b')' => depth = depth.saturating_sub(1),
            b'A' | b'I' if depth == 1 => {
                let rest = &wkt[i..];
                let key_len = if rest.starts_with("AUTHORITY[") {
                    "AUTHORITY[".len()
                } else if rest.starts_with("ID[") {
                    "ID[".len()
                } else {
                    0
                };
                if key_len > 0 {
                    let body = &rest[key_len..];
                    let end = body.find(']').unwrap_or(body.len());
                    let mut parts = body[..end].split(',');
                    let auth = parts.next().map(|s| s.trim().trim_matches('"'));
                    let code = parts.next().map(|s| s.trim().trim_matches('"'));
                    if auth.is_some_and(|a| a.eq_ignore_ascii_case("EPSG"))
                        && let Some(Ok(c)) = code.map(str::parse::<u32>)
                    {
                        last = Some(c);
                    }
                }
            }
            _ => {}
        }
        i += 1;
    }
    last
}

impl fmt::Display for Crs {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.epsg, self.name()) {
            (Some(code), Some(name)) => write!(f, "EPSG:{code} ({name})"),
            (Some(code), None) => write!(f, "EPSG:{code}"),
            (None, Some(name)) => f.write_str(name),
            (None, None) => f.write_str("unknown"),
        }
    }
}

/// A CRS in words for messages: its [`Display`](fmt::Display) form, or
/// "no CRS" when there is none (never Rust debug output).
pub fn label(crs: Option<&Crs>) -> String {
    crs.map_or_else(|| "no CRS".to_owned(), ToString::to_string)
}

/// An EPSG code in words for messages: `EPSG:32615`, or "no EPSG code".
pub fn epsg_label(code: Option<u32>) -> String {
    code.map_or_else(|| "no EPSG code".to_owned(), |c| format!("EPSG:{c}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_are_words_not_debug_output() {
        assert_eq!(label(None), "no CRS");
        assert_eq!(label(Some(&Crs::from_epsg(32615))), "EPSG:32615");
        assert_eq!(epsg_label(Some(2992)), "EPSG:2992");
        assert_eq!(epsg_label(None), "no EPSG code");
    }

    #[test]
    fn utm_zones() {
        assert_eq!(utm_zone_of_epsg(32615), Some((15, true)));
        assert_eq!(utm_zone_of_epsg(32760), Some((60, false)));
        assert_eq!(utm_zone_of_epsg(32600), None);
        assert_eq!(utm_zone_of_epsg(4326), None);
    }

    #[test]
    fn epsg_from_wkt1_outermost_authority() {
        let wkt = r#"PROJCS["WGS 84 / UTM zone 18N",GEOGCS["WGS 84",DATUM["WGS_1984",SPHEROID["WGS 84",6378137,298.257223563,AUTHORITY["EPSG","7030"]],AUTHORITY["EPSG","6326"]],AUTHORITY["EPSG","4326"]],PROJECTION["Transverse_Mercator"],UNIT["metre",1,AUTHORITY["EPSG","9001"]],AUTHORITY["EPSG","32618"]]"#;
        let crs = Crs::from_wkt(wkt);
        assert_eq!(crs.epsg, Some(32618));
        assert_eq!(crs.name(), Some("WGS 84 / UTM zone 18N"));
        assert_eq!(crs.to_string(), "EPSG:32618 (WGS 84 / UTM zone 18N)");
    }

    #[test]
    fn wkt_without_outer_authority_has_no_code() {
        let wkt = r#"PROJCS["NAD83(HARN) / Oregon GIC Lambert (ft)",GEOGCS["NAD83(HARN)",AUTHORITY["EPSG","4152"]],UNIT["foot",0.3048]]"#;
        assert_eq!(Crs::from_wkt(wkt).epsg, None);
    }
}

//! Template captions from scene semantics (MMGEO's text modality).
//!
//! [`ViewStats::from_labels`] summarises a land-cover label image (class
//! fractions, building count, where water and buildings are) and
//! [`caption`] turns the summary into one deterministic English sentence,
//! e.g. "An aerial view from about 250 m (medium altitude), looking
//! straight down, of farmland (55 %), forest (20 %) and grassland (12 %),
//! crossed by roads, with a small patch of water in the north-east."
//!
//! ## Template
//!
//! * time of day, when known: "A night-time aerial view", "An evening
//!   aerial view", else "An aerial view";
//! * altitude: "from about N m" (N rounded to 10 m below 100 m, to 50 m
//!   above) and a band: very low (< 50 m), low (< 150 m), medium (< 400 m),
//!   high (< 1000 m), very high;
//! * viewing angle (off-nadir pitch): "looking straight down" (< 5°),
//!   "looking nearly straight down" (< 15°), "looking obliquely towards
//!   the <compass>" (< 45°), "looking far towards the <compass>";
//! * the dominant classes (`Unknown` excluded) covering at least 5 % of
//!   the image, largest first, at most three, with their percentage; roads
//!   are not listed there but as "crossed by roads" (>= 1 %);
//! * buildings ("N buildings" when counted, else "buildings") and water
//!   (size words: "a small patch of water" < 5 %, "water" < 20 %, "a large
//!   body of water") with a coarse position: the offset of the class
//!   centroid from the image centre, turned into a compass direction with
//!   the heading (image up = heading; exact only for near-nadir views, so
//!   used up to 30° pitch) or, for more oblique views, into image terms
//!   ("at the top left of the image"); "in the centre" when the offset is
//!   below 15 % of the half image size.
//!
//! Label images use the pixel-corner convention; the position is the
//! centroid of the class pixels' centres.

use crate::scene::LandCover;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use skyloc_core::raster::Raster;

/// Number of land-cover classes.
pub const N_CLASSES: usize = LandCover::ALL.len();
/// Smallest fraction of a class named among the dominant ones.
pub const DOMINANT_MIN_FRACTION: f64 = 0.05;
/// Most dominant classes named.
pub const MAX_DOMINANT: usize = 3;
/// Smallest road fraction mentioned.
pub const ROAD_MIN_FRACTION: f64 = 0.01;
/// Smallest building component counted, pixels (smaller ones are noise).
pub const MIN_BUILDING_PX: usize = 4;
/// Largest pitch for which image positions are given as compass
/// directions, degrees.
pub const COMPASS_MAX_PITCH_DEG: f64 = 30.0;
/// Offsets below this fraction of the half image size are "in the centre".
pub const CENTRE_RADIUS: f64 = 0.15;

/// When the view was taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TimeOfDay {
    /// Daylight.
    Day,
    /// Dusk, low sun.
    Evening,
    /// Night.
    Night,
}

/// Where a class is in the image: the centroid of its pixels relative to
/// the image centre, in half-image units (`x` right, `y` **up**, both in
/// `[-1, 1]`), and its pixel fraction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ClassPosition {
    /// Centroid x offset (right positive), half-widths.
    pub x: f64,
    /// Centroid y offset (up positive), half-heights.
    pub y: f64,
    /// Fraction of the image covered.
    pub fraction: f64,
}

/// A semantic summary of one view.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ViewStats {
    /// Pixel fraction of each class, indexed by the [`LandCover`] value
    /// (`fractions[LandCover::Water as usize]`); sums to 1.
    pub fractions: [f64; N_CLASSES],
    /// Camera height above the ground, metres.
    pub altitude_m: f64,
    /// Off-nadir angle of the optical axis, degrees.
    pub pitch_deg: f64,
    /// Compass heading of the image up direction, degrees (0 = north,
    /// clockwise).
    pub heading_deg: f64,
    /// Time of day, when known.
    pub time_of_day: Option<TimeOfDay>,
    /// Number of buildings (4-connected building components of at least
    /// [`MIN_BUILDING_PX`] pixels), when known.
    pub building_count: Option<usize>,
    /// Whether any water is visible.
    pub water_present: bool,
    /// Position of the water pixels, when present.
    pub water: Option<ClassPosition>,
    /// Position of the building pixels, when present.
    pub buildings: Option<ClassPosition>,
}

impl ViewStats {
    /// The statistics of a 1-band label image ([`LandCover`] values; values
    /// out of range count as `Unknown`). `time_of_day` is left `None`.
    pub fn from_labels(
        labels: &Raster<u8>,
        altitude_m: f64,
        pitch_deg: f64,
        heading_deg: f64,
    ) -> Result<Self> {
        let (w, h) = (labels.width, labels.height);
        if labels.bands != 1 || w.checked_mul(h) != Some(labels.data.len()) || w == 0 || h == 0 {
            return Err(Error::params(format!(
                "caption: labels must be a non-empty 1-band raster, got {w} x {h} x {} with {} samples",
                labels.bands,
                labels.data.len()
            )));
        }
        if !(altitude_m.is_finite() && pitch_deg.is_finite() && heading_deg.is_finite()) {
            return Err(Error::params(
                "caption: altitude, pitch and heading must be finite",
            ));
        }
        let mut counts = [0usize; N_CLASSES];
        let mut sums = [[0f64; 2]; N_CLASSES];
        for (i, &v) in labels.data.iter().enumerate() {
            let c = LandCover::from_value(v) as usize;
            counts[c] += 1;
            sums[c][0] += (i % w) as f64 + 0.5;
            sums[c][1] += (i / w) as f64 + 0.5;
        }
        let n = (w * h) as f64;
        let fractions = counts.map(|c| c as f64 / n);
        let position = |class: LandCover| {
            let c = class as usize;
            (counts[c] > 0).then(|| {
                let (cx, cy) = (sums[c][0] / counts[c] as f64, sums[c][1] / counts[c] as f64);
                ClassPosition {
                    x: (cx - w as f64 / 2.0) / (w as f64 / 2.0),
                    y: (h as f64 / 2.0 - cy) / (h as f64 / 2.0),
                    fraction: fractions[c],
                }
            })
        };
        Ok(Self {
            fractions,
            altitude_m,
            pitch_deg,
            heading_deg,
            time_of_day: None,
            building_count: Some(count_components(labels, LandCover::Building as u8)),
            water_present: counts[LandCover::Water as usize] > 0,
            water: position(LandCover::Water),
            buildings: position(LandCover::Building),
        })
    }

    /// The fraction of `class`.
    pub fn fraction(&self, class: LandCover) -> f64 {
        self.fractions.get(class as usize).copied().unwrap_or(0.0)
    }
}

/// 4-connected components of `value` with at least [`MIN_BUILDING_PX`]
/// pixels (iterative flood fill).
fn count_components(labels: &Raster<u8>, value: u8) -> usize {
    let (w, h) = (labels.width, labels.height);
    let mut seen = vec![false; w * h];
    let mut stack = Vec::new();
    let mut count = 0;
    for start in 0..w * h {
        if seen[start] || labels.data[start] != value {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let mut size = 0;
        while let Some(i) = stack.pop() {
            size += 1;
            let (x, y) = (i % w, i / w);
            let mut visit = |j: usize| {
                if !seen[j] && labels.data[j] == value {
                    seen[j] = true;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < w {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - w);
            }
            if y + 1 < h {
                visit(i + w);
            }
        }
        if size >= MIN_BUILDING_PX {
            count += 1;
        }
    }
    count
}

/// English phrase of a class in the dominant list.
fn class_phrase(c: LandCover) -> &'static str {
    match c {
        LandCover::Unknown => "unmapped ground",
        LandCover::Grass => "grassland",
        LandCover::Field => "farmland",
        LandCover::Forest => "forest",
        LandCover::Water => "water",
        LandCover::Road => "roads",
        LandCover::Building => "buildings",
        LandCover::Bare => "bare ground",
        LandCover::Paved => "paved areas",
    }
}

/// The altitude band name (see the module docs).
pub fn altitude_band(altitude_m: f64) -> &'static str {
    match altitude_m {
        a if a < 50.0 => "very low",
        a if a < 150.0 => "low",
        a if a < 400.0 => "medium",
        a if a < 1000.0 => "high",
        _ => "very high",
    }
}

fn rounded_altitude(a: f64) -> f64 {
    if a < 100.0 {
        (a / 10.0).round() * 10.0
    } else {
        (a / 50.0).round() * 50.0
    }
}

const COMPASS: [&str; 8] = [
    "north",
    "north-east",
    "east",
    "south-east",
    "south",
    "south-west",
    "west",
    "north-west",
];

/// The 8-point compass name of a bearing in degrees.
pub fn compass_name(bearing_deg: f64) -> &'static str {
    let i = ((bearing_deg.rem_euclid(360.0) + 22.5) / 45.0).floor() as usize % 8;
    COMPASS[i]
}

/// "in the north-east" / "at the top left of the image" / "in the centre".
fn where_phrase(p: &ClassPosition, stats: &ViewStats) -> String {
    if p.x.hypot(p.y) < CENTRE_RADIUS {
        return "in the centre".into();
    }
    if stats.pitch_deg.abs() <= COMPASS_MAX_PITCH_DEG {
        let bearing = stats.heading_deg + p.x.atan2(p.y).to_degrees();
        return format!("in the {}", compass_name(bearing));
    }
    let vert = if p.y > CENTRE_RADIUS {
        Some("top")
    } else if p.y < -CENTRE_RADIUS {
        Some("bottom")
    } else {
        None
    };
    let horiz = if p.x > CENTRE_RADIUS {
        Some("right")
    } else if p.x < -CENTRE_RADIUS {
        Some("left")
    } else {
        None
    };
    match (vert, horiz) {
        (Some(v), Some(h)) => format!("at the {v} {h} of the image"),
        (Some(v), None) => format!("at the {v} of the image"),
        (None, Some(h)) => format!("on the {h} of the image"),
        (None, None) => "in the centre".into(),
    }
}

fn join_list(items: &[String]) -> String {
    match items {
        [] => String::new(),
        [a] => a.clone(),
        [a, b] => format!("{a} and {b}"),
        [rest @ .., last] => format!("{} and {last}", rest.join(", ")),
    }
}

/// The deterministic caption of `stats` (template in the module docs).
pub fn caption(stats: &ViewStats) -> String {
    let opening = match stats.time_of_day {
        Some(TimeOfDay::Night) => "A night-time aerial view",
        Some(TimeOfDay::Evening) => "An evening aerial view",
        Some(TimeOfDay::Day) => "A daytime aerial view",
        None => "An aerial view",
    };
    let alt = stats.altitude_m.max(0.0);
    let mut s = format!(
        "{opening} from about {} m ({} altitude), ",
        rounded_altitude(alt),
        altitude_band(alt)
    );
    let pitch = stats.pitch_deg.abs();
    let facing = compass_name(stats.heading_deg);
    s += &match pitch {
        p if p < 5.0 => "looking straight down".to_string(),
        p if p < 15.0 => "looking nearly straight down".to_string(),
        p if p < 45.0 => format!("looking obliquely towards the {facing}"),
        _ => format!("looking far towards the {facing}"),
    };
    // Dominant classes.
    let mut classes: Vec<(LandCover, f64)> = LandCover::ALL
        .iter()
        .filter(|c| !matches!(c, LandCover::Unknown | LandCover::Road))
        .map(|&c| (c, stats.fraction(c)))
        .filter(|&(_, f)| f >= DOMINANT_MIN_FRACTION)
        .collect();
    // Stable sort: ties keep the class order.
    classes.sort_by(|a, b| b.1.total_cmp(&a.1));
    classes.truncate(MAX_DOMINANT);
    let named: Vec<String> = classes
        .iter()
        .map(|&(c, f)| format!("{} ({:.0} %)", class_phrase(c), f * 100.0))
        .collect();
    if named.is_empty() {
        s += ", of mixed ground";
    } else {
        s += ", of ";
        s += &join_list(&named);
    }
    if stats.fraction(LandCover::Unknown) > 0.5 {
        s += ", mostly outside the map";
    }
    if stats.fraction(LandCover::Road) >= ROAD_MIN_FRACTION {
        s += ", crossed by roads";
    }
    let mut extras = Vec::new();
    if let Some(p) = &stats.buildings
        && p.fraction > 0.0
    {
        let what = match stats.building_count {
            Some(0) => None,
            Some(1) => Some("a building".to_string()),
            Some(n) => Some(format!("{n} buildings")),
            None => Some("buildings".to_string()),
        };
        if let Some(what) = what {
            extras.push(format!("{what} {}", where_phrase(p, stats)));
        }
    }
    if stats.water_present
        && let Some(p) = &stats.water
    {
        let what = match p.fraction {
            f if f < 0.05 => "a small patch of water",
            f if f < 0.2 => "water",
            _ => "a large body of water",
        };
        extras.push(format!("{what} {}", where_phrase(p, stats)));
    }
    if !extras.is_empty() {
        s += ", with ";
        s += &join_list(&extras);
    }
    s += ".";
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labels(w: usize, h: usize, f: impl Fn(usize, usize) -> LandCover) -> Raster<u8> {
        let data = (0..w * h).map(|i| f(i % w, i / w) as u8).collect();
        Raster::new(w, h, 1, data).unwrap()
    }

    /// Farmland, a forest strip, a road row and a lake in the top-right.
    fn farm(x: usize, y: usize) -> LandCover {
        if y == 50 {
            LandCover::Road
        } else if x >= 80 && y < 15 {
            LandCover::Water
        } else if x < 25 {
            LandCover::Forest
        } else {
            LandCover::Field
        }
    }

    #[test]
    fn statistics_are_exact() {
        let l = labels(100, 100, farm);
        let s = ViewStats::from_labels(&l, 250.0, 0.0, 0.0).unwrap();
        assert!((s.fractions.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!((s.fraction(LandCover::Road) - 0.01).abs() < 1e-12);
        assert!((s.fraction(LandCover::Water) - 0.03).abs() < 1e-12);
        assert!((s.fraction(LandCover::Forest) - 0.2475).abs() < 1e-12);
        let w = s.water.unwrap();
        // Centroid (90, 7.5) in a 100 x 100 image.
        assert!((w.x - 0.8).abs() < 1e-12 && (w.y - 0.85).abs() < 1e-12);
        assert!(s.water_present && s.buildings.is_none());
        assert_eq!(s.building_count, Some(0));
        let bad = Raster::new(2, 2, 3, vec![0u8; 12]).unwrap();
        assert!(ViewStats::from_labels(&bad, 1.0, 0.0, 0.0).is_err());
    }

    #[test]
    fn nadir_caption() {
        let l = labels(100, 100, farm);
        let s = ViewStats::from_labels(&l, 250.0, 0.0, 0.0).unwrap();
        assert_eq!(
            caption(&s),
            "An aerial view from about 250 m (medium altitude), looking straight down, \
             of farmland (71 %) and forest (25 %), crossed by roads, \
             with a small patch of water in the north-east."
        );
        // Heading 180: image top is south, the lake is in the south-west.
        let s = ViewStats {
            heading_deg: 180.0,
            time_of_day: Some(TimeOfDay::Night),
            ..s
        };
        let c = caption(&s);
        assert!(c.starts_with("A night-time aerial view"), "{c}");
        assert!(c.ends_with("water in the south-west."), "{c}");
    }

    #[test]
    fn buildings_count_and_oblique_terms() {
        // Three 3x3 houses at the bottom left, one single-pixel speck.
        let l = labels(60, 40, |x, y| {
            let house =
                |x0: usize, y0: usize| (x0..x0 + 3).contains(&x) && (y0..y0 + 3).contains(&y);
            if house(2, 30) || house(8, 30) || house(2, 35) || (x == 50 && y == 5) {
                LandCover::Building
            } else {
                LandCover::Grass
            }
        });
        let s = ViewStats::from_labels(&l, 80.0, 35.0, 90.0).unwrap();
        assert_eq!(s.building_count, Some(3));
        let c = caption(&s);
        assert!(c.contains("about 80 m (low altitude)"), "{c}");
        assert!(c.contains("looking obliquely towards the east"), "{c}");
        assert!(c.contains("of grassland (99 %)"), "{c}");
        assert!(
            c.contains("3 buildings at the bottom left of the image"),
            "{c}"
        );
        assert!(!c.contains("water"));
        // Same stats, deterministic.
        assert_eq!(c, caption(&s));
    }

    #[test]
    fn bands_and_compass() {
        assert_eq!(altitude_band(30.0), "very low");
        assert_eq!(altitude_band(600.0), "high");
        assert_eq!(altitude_band(1500.0), "very high");
        assert_eq!(compass_name(0.0), "north");
        assert_eq!(compass_name(44.0), "north-east");
        assert_eq!(compass_name(-90.0), "west");
        assert_eq!(compass_name(359.0), "north");
        let l = labels(10, 10, |_, _| LandCover::Unknown);
        let s = ViewStats::from_labels(&l, 1234.0, 60.0, 0.0).unwrap();
        assert_eq!(
            caption(&s),
            "An aerial view from about 1250 m (very high altitude), looking far towards the north, \
             of mixed ground, mostly outside the map."
        );
    }
}

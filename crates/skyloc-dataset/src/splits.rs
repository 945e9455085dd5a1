//! Train / test splits (`spec-dataset.md` §6) and the split files
//! `{same|cross}-area-drone2sate-{train|test}.json`.
//!
//! * Same-area: a seeded shuffle — Fisher–Yates driven by SplitMix64 (for
//!   `i` from `n - 1` down to 1, `j = (next_u64() * (i + 1)) >> 64` as a
//!   128-bit product, swap `i` and `j`) — then the first `n / 5 * 4`
//!   (integer division, as the reference) are train. The reference uses no
//!   seed; we always take one and report it.
//! * Cross-area: by the drone location (loc frame): a vertical line (GTA
//!   default: train where `x < 3375`, i.e. satellite px 7500), a general
//!   half-plane, a polygon, or lists of region names. Satellite tiles are
//!   not split.

use crate::gta::{PairRecord, write_pairs};
use crate::{Error, Result};
use skyloc_core::polygon::Polygon;
use std::path::{Path, PathBuf};

/// The GTA-UAV cross-area line in satellite pixels.
pub const GTA_CROSS_AREA_SATE_PX: f64 = 7500.0;
/// The GTA-UAV cross-area line: train where loc x < `7500 * 0.45` (= 3375,
/// computed as the reference does).
pub const GTA_CROSS_AREA_X: f64 = GTA_CROSS_AREA_SATE_PX * crate::tiles::GTA_LOC_PER_PX;
/// Same-area: `n / SAME_AREA_DEN * SAME_AREA_NUM` records are train.
pub const SAME_AREA_NUM: usize = 4;
/// See [`SAME_AREA_NUM`].
pub const SAME_AREA_DEN: usize = 5;

/// The generator of the shuffle (skyloc-core's, the one implementation).
pub use skyloc_core::rng::SplitMix64;

/// `0..n` shuffled by Fisher–Yates with SplitMix64 seeded with `seed`.
pub fn shuffled_indices(n: usize, seed: u64) -> Vec<usize> {
    let mut v: Vec<usize> = (0..n).collect();
    SplitMix64::new(seed).shuffle(&mut v);
    v
}

/// How records are assigned to train or test.
#[derive(Debug, Clone, PartialEq)]
pub enum SplitRule {
    /// Seeded shuffle, first `n / 5 * 4` train.
    SameArea {
        /// The shuffle seed.
        seed: u64,
    },
    /// Train where the drone loc x is below `x` (GTA: [`GTA_CROSS_AREA_X`]).
    VerticalLine {
        /// The line.
        x: f64,
    },
    /// Train where `normal · loc < offset`.
    HalfPlane {
        /// Line normal.
        normal: [f64; 2],
        /// Line offset.
        offset: f64,
    },
    /// Train where the drone loc is inside the polygon (loc frame).
    Polygon(Polygon),
    /// By region name (the drone image name up to its first `_`, e.g.
    /// `"01"` of `01_0015.JPG`): listed train regions go to train, listed
    /// test regions to test, others are left out.
    Regions {
        /// Train regions.
        train: Vec<String>,
        /// Test regions.
        test: Vec<String>,
    },
}

impl SplitRule {
    /// Whether this is a same-area split (file prefix `same`, else `cross`).
    pub fn is_same_area(&self) -> bool {
        matches!(self, Self::SameArea { .. })
    }

    /// The area rule of its pair files.
    pub fn area(&self) -> crate::layout::Area {
        if self.is_same_area() {
            crate::layout::Area::Same
        } else {
            crate::layout::Area::Cross
        }
    }

    /// The file-name prefix: `"same"` or `"cross"`.
    pub fn prefix(&self) -> &'static str {
        self.area().prefix()
    }
}

/// A split: positions into the input records.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SplitResult {
    /// Train record positions (same-area: shuffled order; else input order).
    pub train: Vec<usize>,
    /// Test record positions.
    pub test: Vec<usize>,
    /// Records in neither (region lists only).
    pub unassigned: Vec<usize>,
    /// The seed used, for same-area splits.
    pub seed: Option<u64>,
}

/// The region of a record: its drone image name up to the first `_`.
pub fn region_of(record: &PairRecord) -> &str {
    record
        .drone_img_name
        .split('_')
        .next()
        .unwrap_or(&record.drone_img_name)
}

/// Split records by `rule` using their `drone_loc_x_y` / region.
pub fn split_records(records: &[PairRecord], rule: &SplitRule) -> Result<SplitResult> {
    let locs: Vec<[f64; 2]> = records.iter().map(|r| r.drone_loc_x_y).collect();
    let regions: Vec<&str> = records.iter().map(region_of).collect();
    split_indices(&locs, &regions, rule)
}

/// Split items given their loc-frame positions and region names (same
/// length; `regions` may be empty unless the rule is
/// [`SplitRule::Regions`]).
pub fn split_indices(locs: &[[f64; 2]], regions: &[&str], rule: &SplitRule) -> Result<SplitResult> {
    let n = locs.len();
    let mut res = SplitResult {
        train: Vec::new(),
        test: Vec::new(),
        unassigned: Vec::new(),
        seed: None,
    };
    let by = |pred: &dyn Fn([f64; 2]) -> bool, res: &mut SplitResult| {
        for (i, &p) in locs.iter().enumerate() {
            if pred(p) {
                res.train.push(i);
            } else {
                res.test.push(i);
            }
        }
    };
    match rule {
        SplitRule::SameArea { seed } => {
            let order = shuffled_indices(n, *seed);
            let k = n / SAME_AREA_DEN * SAME_AREA_NUM;
            res.train = order[..k].to_vec();
            res.test = order[k..].to_vec();
            res.seed = Some(*seed);
        }
        SplitRule::VerticalLine { x } => {
            if !x.is_finite() {
                return Err(Error::params(format!("split: line x {x} is not finite")));
            }
            by(&|p| p[0] < *x, &mut res);
        }
        SplitRule::HalfPlane { normal, offset } => {
            if !(normal.iter().all(|v| v.is_finite()) && offset.is_finite())
                || (normal[0] == 0.0 && normal[1] == 0.0)
            {
                return Err(Error::params(format!(
                    "split: bad half-plane normal {normal:?} offset {offset}"
                )));
            }
            by(&|p| normal[0] * p[0] + normal[1] * p[1] < *offset, &mut res);
        }
        SplitRule::Polygon(poly) => {
            if poly.len() < 3 || poly.area().is_nan() || poly.area() <= 0.0 {
                return Err(Error::params("split: the train polygon has no area"));
            }
            by(&|p| poly.contains_point(p), &mut res);
        }
        SplitRule::Regions { train, test } => {
            if regions.len() != n {
                return Err(Error::params(format!(
                    "split: {} region names for {n} records",
                    regions.len()
                )));
            }
            if let Some(r) = train.iter().find(|r| test.contains(r)) {
                return Err(Error::params(format!(
                    "split: region {r} is in both the train and the test list"
                )));
            }
            for (i, r) in regions.iter().enumerate() {
                if train.iter().any(|t| t == r) {
                    res.train.push(i);
                } else if test.iter().any(|t| t == r) {
                    res.test.push(i);
                } else {
                    res.unassigned.push(i);
                }
            }
        }
    }
    Ok(res)
}

/// Write `{same|cross}-area-drone2sate-{train|test}.json` into `dir` and
/// return their paths `[train, test]`. Errors (naming the file) when either
/// split is empty — the reference silently wrote empty files.
pub fn write_split(
    dir: &Path,
    rule: &SplitRule,
    records: &[PairRecord],
    split: &SplitResult,
) -> Result<[PathBuf; 2]> {
    let prefix = rule.prefix();
    let area = rule.area();
    let train_path = dir.join(crate::layout::pairs_json(area, crate::layout::Half::Train));
    let test_path = dir.join(crate::layout::pairs_json(area, crate::layout::Half::Test));
    for (name, list, path) in [
        ("train", &split.train, &train_path),
        ("test", &split.test, &test_path),
    ] {
        if list.is_empty() {
            return Err(Error::input(
                path,
                format!(
                    "the {prefix}-area {name} split is empty ({} records in all, rule {rule:?})",
                    records.len()
                ),
            ));
        }
    }
    let pick = |list: &[usize]| -> Result<Vec<PairRecord>> {
        list.iter()
            .map(|&i| {
                records
                    .get(i)
                    .cloned()
                    .ok_or_else(|| Error::params(format!("split: record {i} out of range")))
            })
            .collect()
    };
    std::fs::create_dir_all(dir).map_err(|e| skyloc_core::Error::io(dir, e))?;
    write_pairs(&train_path, &pick(&split.train)?)?;
    write_pairs(&test_path, &pick(&split.test)?)?;
    Ok([train_path, test_path])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_reference_values() {
        // SplitMix64 seeded with 0: published first outputs.
        let mut r = SplitMix64::new(0);
        assert_eq!(r.next_u64(), 0xE220_A839_7B1D_CDAF);
        assert_eq!(r.next_u64(), 0x6E78_9E6A_A1B9_65F4);
    }

    #[test]
    fn shuffle_is_a_deterministic_permutation() {
        let a = shuffled_indices(100, 42);
        let b = shuffled_indices(100, 42);
        let c = shuffled_indices(100, 43);
        assert_eq!(a, b);
        assert_ne!(a, c);
        let mut s = a.clone();
        s.sort_unstable();
        assert_eq!(s, (0..100).collect::<Vec<_>>());
        // By hand for n = 2, seed 0: j = below(2) of the first output
        // 0xE220..: top bit 1 -> j = 1: no swap.
        assert_eq!(shuffled_indices(2, 0), vec![0, 1]);
        assert!(shuffled_indices(0, 1).is_empty());
    }

    #[test]
    fn cross_line_is_3375() {
        assert_eq!(GTA_CROSS_AREA_X, 3375.0);
    }

    #[test]
    fn same_area_counts() {
        let locs = vec![[0.0, 0.0]; 13];
        let s = split_indices(&locs, &[], &SplitRule::SameArea { seed: 7 }).unwrap();
        // 13 / 5 * 4 = 8 (the reference's integer rule).
        assert_eq!(s.train.len(), 8);
        assert_eq!(s.test.len(), 5);
        assert_eq!(s.seed, Some(7));
    }

    #[test]
    fn cross_area_rules() {
        let locs = vec![[3374.9, 0.0], [3375.0, 0.0], [10.0, 5000.0]];
        let s = split_indices(
            &locs,
            &[],
            &SplitRule::VerticalLine {
                x: GTA_CROSS_AREA_X,
            },
        )
        .unwrap();
        assert_eq!((s.train, s.test), (vec![0, 2], vec![1]));
        let h = SplitRule::HalfPlane {
            normal: [0.0, 1.0],
            offset: 100.0,
        };
        let s = split_indices(&locs, &[], &h).unwrap();
        assert_eq!((s.train, s.test), (vec![0, 1], vec![2]));
        let poly = SplitRule::Polygon(Polygon::axis_aligned_rect([0.0, 4000.0], [100.0, 6000.0]));
        let s = split_indices(&locs, &[], &poly).unwrap();
        assert_eq!(s.train, vec![2]);
        let reg = SplitRule::Regions {
            train: vec!["01".into()],
            test: vec!["02".into()],
        };
        let s = split_indices(&locs, &["01", "02", "03"], &reg).unwrap();
        assert_eq!((s.train, s.test, s.unassigned), (vec![0], vec![1], vec![2]));
        assert!(split_indices(&locs, &["01"], &reg).is_err());
        assert!(split_indices(&locs, &[], &SplitRule::VerticalLine { x: f64::NAN }).is_err());
    }

    #[test]
    fn empty_split_is_an_error_naming_it() {
        let rec = PairRecord {
            drone_img_dir: "d".into(),
            drone_img_name: "01_1.png".into(),
            drone_loc_x_y: [10.0, 10.0],
            sate_img_dir: "s".into(),
            pair_pos_sate_img_list: vec![],
            pair_pos_sate_weight_list: vec![],
            pair_pos_sate_loc_x_y_list: vec![],
            pair_pos_semipos_sate_img_list: vec![],
            pair_pos_semipos_sate_weight_list: vec![],
            pair_pos_semipos_sate_loc_x_y_list: vec![],
            drone_metadata: None,
            drone_lidar_dir: None,
            drone_lidar_name: None,
            drone_depth_dir: None,
            drone_depth_name: None,
            drone_img_desc: None,
            extra: Default::default(),
        };
        let recs = vec![rec.clone(), rec];
        let rule = SplitRule::VerticalLine {
            x: GTA_CROSS_AREA_X,
        };
        let s = split_records(&recs, &rule).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let e = write_split(dir.path(), &rule, &recs, &s)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("cross-area-drone2sate-test.json") && e.contains("test split is empty"),
            "{e}"
        );
        let rule = SplitRule::HalfPlane {
            normal: [1.0, 0.0],
            offset: 10.5,
        };
        let mut recs2 = recs.clone();
        recs2[1].drone_loc_x_y = [11.0, 0.0];
        let s = split_records(&recs2, &rule).unwrap();
        let [a, b] = write_split(dir.path(), &rule, &recs2, &s).unwrap();
        assert!(a.ends_with("cross-area-drone2sate-train.json"));
        assert_eq!(
            crate::gta::read_pairs(&b).unwrap()[0].drone_loc_x_y,
            [11.0, 0.0]
        );
    }
}

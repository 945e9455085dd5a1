//! 6-DoF localisation: pose files, errors, threshold presets, recall per
//! condition (long-term visual localisation benchmark conventions).
//!
//! * Pose files: one line per image, `name qw qx qy qz tx ty tz`,
//!   quaternion scalar-first, world-to-camera (`x_cam = R x_world + t`), or
//!   with the camera centre `C` instead of `t` ([`PoseFileKind::CameraCenter`]).
//!   Blank lines and lines starting with `#` are skipped.
//! * Position error `|C_est - C_gt|` (m); rotation error
//!   `acos(clip((tr(R_gt^T R_est) - 1)/2, -1, 1))` in degrees.
//! * A query with no estimate fails every threshold (error infinity, 180 deg)
//!   and counts in the denominator.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use serde::Serialize;
use skyloc_core::pose::{Pose, Quat};

use crate::error::read_text;
use crate::stats::median;
use crate::{Error, Result};

/// Largest accepted deviation of `|q|` from 1 in a pose file; larger is bad
/// input (files written with 6 significant digits pass easily).
pub const QUAT_NORM_TOLERANCE: f64 = 1e-3;
/// Rotation error assigned to a query without an estimate (degrees).
pub const MISSING_ROTATION_DEG: f64 = 180.0;
const FIELDS_PER_LINE: usize = 8;

/// What the last three numbers of a pose line are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, schemars::JsonSchema)]
pub enum PoseFileKind {
    /// `t` of the world-to-camera pose (hloc / benchmark submission format).
    WorldToCamera,
    /// The camera centre `C` in the world (some datasets).
    CameraCenter,
}

/// One pose of a file, with where it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseRecord {
    /// Image name.
    pub name: String,
    /// World-to-camera pose.
    pub pose: Pose,
    /// 1-based line in the file.
    pub line: usize,
}

/// The poses of one file, in file order, names unique.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseSet {
    /// The file (for error messages).
    pub path: PathBuf,
    /// The records.
    pub records: Vec<PoseRecord>,
    index: HashMap<String, usize>,
}

impl PoseSet {
    /// The pose of `name`.
    pub fn get(&self, name: &str) -> Option<&PoseRecord> {
        self.index.get(name).and_then(|&i| self.records.get(i))
    }

    /// Number of poses.
    pub fn len(&self) -> usize {
        self.records.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.records.is_empty()
    }
}

/// Parses pose text; `path` only names the source in errors. Errors (with
/// the line) on a malformed line, non-finite number, non-unit quaternion
/// (`||q| - 1| > QUAT_NORM_TOLERANCE`) or duplicate name.
pub fn parse_poses(text: &str, path: &Path, kind: PoseFileKind) -> Result<PoseSet> {
    let mut records = Vec::new();
    let mut index = HashMap::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let l = raw.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = l.split_whitespace().collect();
        if f.len() != FIELDS_PER_LINE {
            return Err(Error::line(
                path,
                line,
                format!(
                    "expected 'name qw qx qy qz tx ty tz', got {} fields",
                    f.len()
                ),
            ));
        }
        let mut v = [0.0f64; FIELDS_PER_LINE - 1];
        for (slot, s) in v.iter_mut().zip(f.iter().skip(1)) {
            *slot = s
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| Error::line(path, line, format!("'{s}' is not a finite number")))?;
        }
        let [qw, qx, qy, qz, a, b, c] = v;
        let norm = (qw * qw + qx * qx + qy * qy + qz * qz).sqrt();
        if (norm - 1.0).abs() > QUAT_NORM_TOLERANCE {
            return Err(Error::line(
                path,
                line,
                format!("quaternion norm {norm} is not 1 (tolerance {QUAT_NORM_TOLERANCE})"),
            ));
        }
        let q = Quat::new(qw, qx, qy, qz).map_err(|e| Error::line(path, line, e.to_string()))?;
        let pose = match kind {
            PoseFileKind::WorldToCamera => Pose::new(q, [a, b, c]),
            PoseFileKind::CameraCenter => Pose::from_rotation_and_center(q, [a, b, c]),
        };
        let name = f.first().copied().unwrap_or_default().to_string();
        if let Some(&first) = index.get(&name) {
            let first_line = records.get(first).map_or(0, |r: &PoseRecord| r.line);
            return Err(Error::line(
                path,
                line,
                format!("duplicate name '{name}' (first on line {first_line})"),
            ));
        }
        index.insert(name.clone(), records.len());
        records.push(PoseRecord { name, pose, line });
    }
    Ok(PoseSet {
        path: path.to_path_buf(),
        records,
        index,
    })
}

/// One world-to-camera line of a pose file, `name qw qx qy qz tx ty tz\n`,
/// every number in Rust's shortest round-trip form, so each reads back as
/// the same `f64` ([`parse_poses`] then renormalises the quaternion).
pub fn pose_line(name: &str, pose: &Pose) -> String {
    let [qw, qx, qy, qz] = pose.rotation.to_array();
    let [tx, ty, tz] = pose.translation;
    format!("{name} {qw} {qx} {qy} {qz} {tx} {ty} {tz}\n")
}

/// Reads a pose file (see [`parse_poses`]).
pub fn read_poses(path: &Path, kind: PoseFileKind) -> Result<PoseSet> {
    parse_poses(&read_text(path)?, path, kind)
}

/// Errors of one query.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct PoseError {
    /// Image name.
    pub name: String,
    /// Position error (m); infinity when missing (null in JSON).
    #[schemars(with = "Option<f64>")]
    pub position_m: f64,
    /// Rotation error (deg); 180 when missing.
    pub rotation_deg: f64,
    /// Whether an estimate exists.
    pub localized: bool,
}

/// Rotation error in degrees, `acos(clip((tr(R_gt^T R_est) - 1)/2))`.
pub fn rotation_error_deg(gt: &Pose, est: &Pose) -> f64 {
    let a = gt.rotation_matrix();
    let b = est.rotation_matrix();
    // tr(A^T B) = sum_ij A_ij B_ij
    let tr: f64 = (0..3)
        .flat_map(|i| (0..3).map(move |j| (i, j)))
        .map(|(i, j)| a[i][j] * b[i][j])
        .sum();
    ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Position error `|C_est - C_gt|`.
pub fn position_error(gt: &Pose, est: &Pose) -> f64 {
    let a = gt.camera_center();
    let b = est.camera_center();
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Errors of `est` against `gt`, index by index (`name` = the index): a
/// `None` estimate is a failure (infinite position error,
/// [`MISSING_ROTATION_DEG`], not localised), as in [`pose_errors`].
/// Extra entries of the longer slice are ignored.
pub fn pose_errors_indexed(gt: &[Pose], est: &[Option<Pose>]) -> Vec<PoseError> {
    gt.iter()
        .zip(est)
        .enumerate()
        .map(|(i, (g, e))| match e {
            Some(e) => PoseError {
                name: i.to_string(),
                position_m: position_error(g, e),
                rotation_deg: rotation_error_deg(g, e),
                localized: true,
            },
            None => PoseError {
                name: i.to_string(),
                position_m: f64::INFINITY,
                rotation_deg: MISSING_ROTATION_DEG,
                localized: false,
            },
        })
        .collect()
}

/// Errors of every ground-truth query (in ground-truth order). An estimate
/// whose name is not in the ground truth is an error naming its file and line.
pub fn pose_errors(gt: &PoseSet, est: &PoseSet) -> Result<Vec<PoseError>> {
    if gt.is_empty() {
        return Err(Error::file(
            &gt.path,
            "no ground-truth pose: empty query set",
        ));
    }
    if let Some(r) = est.records.iter().find(|r| gt.get(&r.name).is_none()) {
        return Err(Error::line(
            &est.path,
            r.line,
            format!(
                "'{}' is not in the ground truth {}",
                r.name,
                gt.path.display()
            ),
        ));
    }
    Ok(gt
        .records
        .iter()
        .map(|g| match est.get(&g.name) {
            Some(e) => PoseError {
                name: g.name.clone(),
                position_m: position_error(&g.pose, &e.pose),
                rotation_deg: rotation_error_deg(&g.pose, &e.pose),
                localized: true,
            },
            None => PoseError {
                name: g.name.clone(),
                position_m: f64::INFINITY,
                rotation_deg: MISSING_ROTATION_DEG,
                localized: false,
            },
        })
        .collect())
}

/// A (metres, degrees) threshold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Threshold {
    /// Position bound (m).
    pub meters: f64,
    /// Rotation bound (deg).
    pub degrees: f64,
}

/// How errors are compared with thresholds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, schemars::JsonSchema)]
pub enum Comparison {
    /// `error < bound` (hloc).
    Strict,
    /// `error <= bound` (kapture); the default of [`evaluate_poses`] callers
    /// must be stated in the report.
    Inclusive,
}

impl Comparison {
    fn within(self, e: f64, bound: f64) -> bool {
        match self {
            Comparison::Strict => e < bound,
            Comparison::Inclusive => e <= bound,
        }
    }
}

const fn th(meters: f64, degrees: f64) -> Threshold {
    Threshold { meters, degrees }
}

/// Names of the threshold presets.
pub const PRESET_NAMES: [&str; 8] = [
    "aachen_v1_1",
    "robotcar",
    "cmu",
    "aachen_v1_0_night",
    "inloc",
    "gangnam",
    "seven_scenes",
    "cambridge",
];

/// Threshold set of a named benchmark (see [`PRESET_NAMES`]).
pub fn preset(name: &str) -> Option<Vec<Threshold>> {
    let standard = vec![th(0.25, 2.0), th(0.5, 5.0), th(5.0, 10.0)];
    Some(match name {
        "aachen_v1_1" | "robotcar" | "cmu" => standard,
        "aachen_v1_0_night" => vec![th(0.5, 2.0), th(1.0, 5.0), th(5.0, 10.0)],
        "inloc" => vec![th(0.25, 10.0), th(0.5, 10.0), th(1.0, 10.0)],
        "gangnam" | "hyundai" => vec![th(0.1, 1.0), th(0.25, 2.0), th(1.0, 5.0)],
        "seven_scenes" | "cambridge" => {
            let mut v = vec![th(0.05, 5.0)];
            v.extend(standard);
            v
        }
        _ => return None,
    })
}

/// Parses custom bins `"0.25,2;0.5,5;5,10"` (metres,degrees pairs).
pub fn parse_thresholds(s: &str) -> Result<Vec<Threshold>> {
    s.split(';')
        .filter(|p| !p.trim().is_empty())
        .map(|p| {
            let (m, d) = p.split_once(',').ok_or_else(|| {
                Error::invalid(format!("threshold '{p}' is not 'metres,degrees'"))
            })?;
            let m: f64 = m
                .trim()
                .parse()
                .map_err(|_| Error::invalid(format!("bad metres in '{p}'")))?;
            let d: f64 = d
                .trim()
                .parse()
                .map_err(|_| Error::invalid(format!("bad degrees in '{p}'")))?;
            if !(m >= 0.0 && d >= 0.0) {
                return Err(Error::invalid(format!("negative or NaN threshold '{p}'")));
            }
            Ok(th(m, d))
        })
        .collect()
}

/// Recall at one threshold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct ThresholdRecall {
    /// The threshold.
    pub threshold: Threshold,
    /// Percentage of all queries within both bounds.
    pub percent: f64,
}

/// Localisation metrics of a set of queries.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct PoseMetrics {
    /// Queries (ground-truth images).
    pub queries: usize,
    /// Queries with an estimate.
    pub localized: usize,
    /// Comparison used.
    pub comparison: Comparison,
    /// Recall per threshold (percent of all queries).
    pub recall: Vec<ThresholdRecall>,
    /// Median position error over all queries (missing = infinity; null in
    /// JSON when not finite).
    #[schemars(with = "Option<f64>")]
    pub median_position_m: f64,
    /// Median rotation error over all queries (missing = 180; NaN, null in
    /// JSON, without queries).
    #[schemars(with = "Option<f64>")]
    pub median_rotation_deg: f64,
    /// Median position error over localised queries (NaN when none; null
    /// in JSON).
    #[schemars(with = "Option<f64>")]
    pub median_position_localized_m: f64,
    /// Median rotation error over localised queries (NaN when none; null
    /// in JSON).
    #[schemars(with = "Option<f64>")]
    pub median_rotation_localized_deg: f64,
}

/// Recall per threshold and medians (numpy median: mean of the two middle
/// values for an even count).
pub fn evaluate_poses(
    errors: &[PoseError],
    thresholds: &[Threshold],
    cmp: Comparison,
) -> Result<PoseMetrics> {
    if errors.is_empty() {
        return Err(Error::invalid("empty query set"));
    }
    let n = errors.len() as f64;
    let recall = thresholds
        .iter()
        .map(|&t| ThresholdRecall {
            threshold: t,
            percent: 100.0
                * errors
                    .iter()
                    .filter(|e| {
                        cmp.within(e.position_m, t.meters) && cmp.within(e.rotation_deg, t.degrees)
                    })
                    .count() as f64
                / n,
        })
        .collect();
    let pos: Vec<f64> = errors.iter().map(|e| e.position_m).collect();
    let rot: Vec<f64> = errors.iter().map(|e| e.rotation_deg).collect();
    let lpos: Vec<f64> = errors
        .iter()
        .filter(|e| e.localized)
        .map(|e| e.position_m)
        .collect();
    let lrot: Vec<f64> = errors
        .iter()
        .filter(|e| e.localized)
        .map(|e| e.rotation_deg)
        .collect();
    Ok(PoseMetrics {
        queries: errors.len(),
        localized: lpos.len(),
        comparison: cmp,
        recall,
        median_position_m: median(&pos).unwrap_or(f64::NAN),
        median_rotation_deg: median(&rot).unwrap_or(f64::NAN),
        median_position_localized_m: median(&lpos).unwrap_or(f64::NAN),
        median_rotation_localized_deg: median(&lrot).unwrap_or(f64::NAN),
    })
}

/// Reads a condition map: `name condition` per line (whitespace separated;
/// blank and `#` lines skipped). Errors name the line.
pub fn read_condition_map(path: &Path) -> Result<HashMap<String, String>> {
    let text = read_text(path)?;
    let mut out = HashMap::new();
    for (i, raw) in text.lines().enumerate() {
        let l = raw.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = l.split_whitespace().collect();
        let [name, cond] = f.as_slice() else {
            return Err(Error::line(path, i + 1, "expected 'name condition'"));
        };
        if out
            .insert((*name).to_string(), (*cond).to_string())
            .is_some()
        {
            return Err(Error::line(path, i + 1, format!("duplicate name '{name}'")));
        }
    }
    Ok(out)
}

/// Pooled and per-condition metrics.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct ConditionMetrics {
    /// All queries.
    pub all: PoseMetrics,
    /// Per condition, sorted by name.
    pub conditions: BTreeMap<String, PoseMetrics>,
}

/// Metrics per condition. Every query must have a condition.
pub fn evaluate_by_condition(
    errors: &[PoseError],
    conditions: &HashMap<String, String>,
    thresholds: &[Threshold],
    cmp: Comparison,
) -> Result<ConditionMetrics> {
    let all = evaluate_poses(errors, thresholds, cmp)?;
    let mut groups: BTreeMap<&str, Vec<PoseError>> = BTreeMap::new();
    for e in errors {
        let c = conditions
            .get(&e.name)
            .ok_or_else(|| Error::invalid(format!("query '{}' has no condition", e.name)))?;
        groups.entry(c.as_str()).or_default().push(e.clone());
    }
    let mut out = BTreeMap::new();
    for (c, es) in groups {
        out.insert(c.to_string(), evaluate_poses(&es, thresholds, cmp)?);
    }
    Ok(ConditionMetrics {
        all,
        conditions: out,
    })
}

/// The benchmark's table cell `a / b / c` (percent, one decimal).
pub fn recall_cell(m: &PoseMetrics) -> String {
    m.recall
        .iter()
        .map(|r| format!("{:.1}", r.percent))
        .collect::<Vec<_>>()
        .join(" / ")
}

/// Markdown table: one row per condition plus "all", columns = the
/// threshold triple and the medians; header states the comparison.
pub fn pose_markdown(title: &str, m: &ConditionMetrics) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let th: Vec<String> = m
        .all
        .recall
        .iter()
        .map(|r| format!("{}m, {}°", r.threshold.meters, r.threshold.degrees))
        .collect();
    let cmp = match m.all.comparison {
        Comparison::Strict => "error < bound (hloc)",
        Comparison::Inclusive => "error <= bound (kapture)",
    };
    let _ = writeln!(s, "## {title}\n");
    let _ = writeln!(
        s,
        "- Success: position and rotation both within the bound, {cmp}; percent of all queries; missing estimate = failure (inf m, 180°)"
    );
    let _ = writeln!(
        s,
        "- Rotation error acos((tr(R_gt^T R_est)-1)/2); position error |C_est - C_gt| in metres; medians as numpy\n"
    );
    let _ = writeln!(
        s,
        "| condition | {} | median m / ° (all) | median m / ° (localised) | localised |",
        th.join(" / ")
    );
    let _ = writeln!(s, "|---|---|---|---|---|");
    let row = |c: &str, p: &PoseMetrics| {
        format!(
            "| {c} | {} | {:.3} / {:.2} | {:.3} / {:.2} | {}/{} |",
            recall_cell(p),
            p.median_position_m,
            p.median_rotation_deg,
            p.median_position_localized_m,
            p.median_rotation_localized_deg,
            p.localized,
            p.queries
        )
    };
    for (c, p) in &m.conditions {
        let _ = writeln!(s, "{}", row(c, p));
    }
    let _ = writeln!(s, "{}", row("all", &m.all));
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("est.txt")
    }

    #[test]
    fn pose_line_reads_back_bit_for_bit() {
        let q = Quat::new(0.3, -0.1, 0.7, 0.2).unwrap();
        let pose = Pose::new(q, [1.0 / 3.0, -2.5e-7, 123_456.789_012_345]);
        let text = pose_line("frame_1", &pose);
        assert!(text.ends_with('\n'));
        let set = parse_poses(&text, p(), PoseFileKind::WorldToCamera).unwrap();
        assert_eq!(set.records[0].name, "frame_1");
        assert_eq!(set.records[0].pose.translation, pose.translation);
        assert!(set.records[0].pose.rotation.angle_to(&pose.rotation) < 1e-12);
        let numbers: Vec<f64> = text
            .split_whitespace()
            .skip(1)
            .map(|s| s.parse().unwrap())
            .collect();
        assert_eq!(numbers[..4], pose.rotation.to_array());
    }

    #[test]
    fn parse_and_errors() {
        let gt = parse_poses(
            "# comment\na 1 0 0 0 0 0 0\nb 1 0 0 0 1 2 3\nc 1 0 0 0 0 0 0\n",
            Path::new("gt.txt"),
            PoseFileKind::WorldToCamera,
        )
        .unwrap();
        // a: rotated 12 deg about z. b: exact. c: missing.
        let h = (6f64.to_radians()).cos();
        let s = (6f64.to_radians()).sin();
        let est = parse_poses(
            &format!("a {h} 0 0 {s} 0 0 0\nb 1 0 0 0 1 2 3\n"),
            p(),
            PoseFileKind::WorldToCamera,
        )
        .unwrap();
        let e = pose_errors(&gt, &est).unwrap();
        assert!(e[0].position_m.abs() < 1e-12);
        assert!((e[0].rotation_deg - 12.0).abs() < 1e-9);
        assert_eq!(e[1].position_m, 0.0);
        assert!(e[1].rotation_deg.abs() < 1e-6);
        assert!(!e[2].localized && e[2].position_m.is_infinite() && e[2].rotation_deg == 180.0);
        let th = preset("aachen_v1_1").unwrap();
        let m = evaluate_poses(&e, &th, Comparison::Strict).unwrap();
        // a fails (12 deg), b passes all, c fails.
        let pct: Vec<f64> = m.recall.iter().map(|r| r.percent).collect();
        assert!((pct[0] - 100.0 / 3.0).abs() < 1e-9 && (pct[2] - 100.0 / 3.0).abs() < 1e-9);
        // Boundary: exactly at the bound passes only the inclusive comparison.
        let edge = [PoseError {
            name: "e".into(),
            position_m: 0.25,
            rotation_deg: 2.0,
            localized: true,
        }];
        assert_eq!(
            evaluate_poses(&edge, &th, Comparison::Strict)
                .unwrap()
                .recall[0]
                .percent,
            0.0
        );
        assert_eq!(
            evaluate_poses(&edge, &th, Comparison::Inclusive)
                .unwrap()
                .recall[0]
                .percent,
            100.0
        );
        assert_eq!(m.localized, 2);
        assert!(m.median_position_m == 0.0);
        assert_eq!(m.median_rotation_deg, e[0].rotation_deg);
        assert!((m.median_rotation_localized_deg - e[0].rotation_deg / 2.0).abs() < 1e-6);
    }

    #[test]
    fn camera_center_variant() {
        // 90 deg about z; centre (1, 2, 3) -> t = -R C.
        let c = std::f64::consts::FRAC_1_SQRT_2;
        let a = parse_poses(
            &format!("x {c} 0 0 {c} 1 2 3"),
            p(),
            PoseFileKind::CameraCenter,
        )
        .unwrap();
        let cc = a.records[0].pose.camera_center();
        assert!(
            (cc[0] - 1.0).abs() < 1e-12
                && (cc[1] - 2.0).abs() < 1e-12
                && (cc[2] - 3.0).abs() < 1e-12
        );
        let b = parse_poses(
            &format!("x {c} 0 0 {c} 1 2 3"),
            p(),
            PoseFileKind::WorldToCamera,
        )
        .unwrap();
        assert!((b.records[0].pose.camera_center()[0] - 1.0).abs() > 0.5);
    }

    #[test]
    fn bad_lines_name_file_and_line() {
        let k = PoseFileKind::WorldToCamera;
        for (text, want) in [
            ("a 1 0 0 0 0 0 0\nb 2 0 0 0 0 0 0\n", "est.txt:2"),
            ("a 1 0 0 0 0 0\n", "est.txt:1"),
            ("a 1 0 0 0 0 0 0\n\na 1 0 0 0 0 0 0\n", "est.txt:3"),
            ("a 1 0 0 0 0 0 nan\n", "est.txt:1"),
            ("a 1 0 0 0 0 0 x\n", "est.txt:1"),
        ] {
            let e = parse_poses(text, p(), k).unwrap_err().to_string();
            assert!(e.starts_with(want), "{e}");
        }
        // slightly off unit (printed with 4 digits) is fine
        assert!(parse_poses("a 0.7071 0 0 0.7071 0 0 0", p(), k).is_ok());
        let gt = parse_poses("a 1 0 0 0 0 0 0", Path::new("gt.txt"), k).unwrap();
        let est = parse_poses("a 1 0 0 0 0 0 0\nzz 1 0 0 0 0 0 0", p(), k).unwrap();
        let e = pose_errors(&gt, &est).unwrap_err().to_string();
        assert!(e.starts_with("est.txt:2") && e.contains("zz"), "{e}");
    }

    #[test]
    fn presets_and_conditions() {
        for n in PRESET_NAMES {
            assert!(preset(n).is_some(), "{n}");
        }
        assert_eq!(preset("inloc").unwrap()[0], th(0.25, 10.0));
        assert_eq!(preset("seven_scenes").unwrap()[0], th(0.05, 5.0));
        assert_eq!(
            parse_thresholds("0.25,2;0.5,5").unwrap(),
            vec![th(0.25, 2.0), th(0.5, 5.0)]
        );
        assert!(parse_thresholds("0.25").is_err());
        let errs = vec![
            PoseError {
                name: "d".into(),
                position_m: 0.1,
                rotation_deg: 1.0,
                localized: true,
            },
            PoseError {
                name: "n".into(),
                position_m: 1.0,
                rotation_deg: 1.0,
                localized: true,
            },
        ];
        let cond: HashMap<String, String> = [("d", "day"), ("n", "night")]
            .iter()
            .map(|(a, b)| (a.to_string(), b.to_string()))
            .collect();
        let m = evaluate_by_condition(
            &errs,
            &cond,
            &preset("aachen_v1_1").unwrap(),
            Comparison::Strict,
        )
        .unwrap();
        assert_eq!(recall_cell(&m.conditions["day"]), "100.0 / 100.0 / 100.0");
        assert_eq!(recall_cell(&m.conditions["night"]), "0.0 / 0.0 / 100.0");
        assert_eq!(recall_cell(&m.all), "50.0 / 50.0 / 100.0");
        let md = pose_markdown("t", &m);
        assert!(md.contains("| night | 0.0 / 0.0 / 100.0 |"), "{md}");
    }
}

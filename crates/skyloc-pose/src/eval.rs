//! Evaluation of estimated poses against ground truth: position RMSE, max
//! and std (LumiLoc table 2 layout), medians, and 6-DoF threshold accuracy
//! (the errors and the threshold rule are `skyloc_metrics::pose`'s).

use serde::{Deserialize, Serialize};
use skyloc_core::pose::Pose;
use skyloc_metrics::pose::{Comparison, Threshold, evaluate_poses, pose_errors_indexed};
use skyloc_metrics::stats::error_stats;

use crate::Result;

/// 6-DoF thresholds for UAV localisation at 100-300 m altitude (metres,
/// degrees): tighter than GNSS-free navigation needs at the top, loose
/// enough at the bottom to count "the right neighbourhood".
pub const UAV_THRESHOLDS: [(f64, f64); 4] = [(5.0, 5.0), (10.0, 10.0), (25.0, 10.0), (50.0, 20.0)];

/// One row of the pose table: a method under a condition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseRow {
    /// Method (e.g. "regression + ICP").
    pub method: String,
    /// Condition (e.g. "day", "night").
    pub condition: String,
    /// Frames evaluated.
    pub frames: usize,
    /// Frames with a pose (the others count as failures).
    pub localised: usize,
    /// Position RMSE over localised frames, metres.
    pub rmse_m: f64,
    /// Largest position error over localised frames, metres.
    pub max_m: f64,
    /// Population standard deviation of the position errors, metres.
    pub std_m: f64,
    /// Median position error over localised frames, metres.
    pub median_m: f64,
    /// Median rotation error over localised frames, degrees.
    pub median_rot_deg: f64,
    /// Percent of all frames within each of [`UAV_THRESHOLDS`].
    pub accuracy: Vec<f64>,
}

/// Evaluates `estimates` (one per ground-truth pose, `None` = not
/// localised) as `method` under `condition`.
pub fn evaluate(
    method: &str,
    condition: &str,
    gt: &[Pose],
    estimates: &[Option<Pose>],
) -> Result<PoseRow> {
    if gt.len() != estimates.len() {
        return Err(crate::Error::param(
            "estimates",
            format!("{} estimates for {} poses", estimates.len(), gt.len()),
        ));
    }
    let errors = pose_errors_indexed(gt, estimates);
    let thresholds: Vec<Threshold> = UAV_THRESHOLDS
        .iter()
        .map(|&(meters, degrees)| Threshold { meters, degrees })
        .collect();
    let m = evaluate_poses(&errors, &thresholds, Comparison::Inclusive)?;
    let pos: Vec<f64> = errors
        .iter()
        .filter(|e| e.localized)
        .map(|e| e.position_m)
        .collect();
    let (rmse, max, std) = if pos.is_empty() {
        (f64::NAN, f64::NAN, f64::NAN)
    } else {
        let s = error_stats(&pos)?;
        (s.rmse, s.max, s.std_population)
    };
    Ok(PoseRow {
        method: method.to_owned(),
        condition: condition.to_owned(),
        frames: gt.len(),
        localised: m.localized,
        rmse_m: rmse,
        max_m: max,
        std_m: std,
        median_m: m.median_position_localized_m,
        median_rot_deg: m.median_rotation_localized_deg,
        accuracy: m.recall.iter().map(|r| r.percent).collect(),
    })
}

/// The rows as a markdown table.
pub fn markdown(rows: &[PoseRow]) -> String {
    let mut s = String::from(
        "| method | condition | localised | RMSE m | max m | std m | median m | median deg |",
    );
    for (m, d) in UAV_THRESHOLDS {
        s.push_str(&format!(" {m} m, {d} deg |"));
    }
    s.push_str("\n|---|---|---|---|---|---|---|---|");
    s.push_str(&"---|".repeat(UAV_THRESHOLDS.len()));
    s.push('\n');
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {}/{} | {:.1} | {:.1} | {:.1} | {:.1} | {:.2} |",
            r.method,
            r.condition,
            r.localised,
            r.frames,
            r.rmse_m,
            r.max_m,
            r.std_m,
            r.median_m,
            r.median_rot_deg
        ));
        for a in &r.accuracy {
            s.push_str(&format!(" {a:.1} |"));
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use skyloc_core::pose::Quat;

    #[test]
    fn rows_match_a_hand_computation() {
        let gt: Vec<Pose> = (0..4)
            .map(|i| Pose::from_rotation_and_center(Quat::IDENTITY, [i as f64, 0.0, 100.0]))
            .collect();
        // Errors 3 m, 4 m, 60 m (position only), and one failure.
        let est = vec![
            Some(Pose::from_rotation_and_center(
                Quat::IDENTITY,
                [3.0, 0.0, 100.0],
            )),
            Some(Pose::from_rotation_and_center(
                Quat::IDENTITY,
                [1.0, 4.0, 100.0],
            )),
            Some(Pose::from_rotation_and_center(
                Quat::IDENTITY,
                [2.0, 0.0, 160.0],
            )),
            None,
        ];
        let r = evaluate("m", "day", &gt, &est).unwrap();
        assert_eq!((r.frames, r.localised), (4, 3));
        let rmse = ((9.0 + 16.0 + 3600.0) / 3.0f64).sqrt();
        assert!((r.rmse_m - rmse).abs() < 1e-9);
        assert!((r.max_m - 60.0).abs() < 1e-9);
        assert!((r.median_m - 4.0).abs() < 1e-9);
        // 5 m: 2 of 4; 50 m: still 2 of 4 (60 m is out, the failure too).
        assert_eq!(r.accuracy, vec![50.0, 50.0, 50.0, 50.0]);
        assert!(markdown(&[r]).contains("| m | day | 3/4 |"));
        assert!(evaluate("m", "day", &gt, &est[..2]).is_err());
    }
}

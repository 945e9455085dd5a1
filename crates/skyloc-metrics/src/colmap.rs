//! Pose readers for COLMAP `images.txt` and kapture `trajectories.txt`,
//! returning the same [`PoseSet`] as the plain pose files of [`crate::pose`].
//!
//! * COLMAP `images.txt`: per image two lines,
//!   `IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME` then the `POINTS2D` line
//!   (which may be empty). Comment lines start with `#`. The pose is
//!   world-to-camera, quaternion scalar-first, as in skyloc. The image name
//!   is the pose name (no whitespace allowed in it).
//! * kapture `trajectories.txt`: `timestamp, device_id, qw, qx, qy, qz, tx,
//!   ty, tz` (comma separated, `#` comments), world-to-device. The pose name
//!   is the image path from a `records_camera.txt` map
//!   (`timestamp, device_id, image_path`) when given, else
//!   `timestamp/device_id`.
//!
//! Both readers validate their own fields and then hand one
//! `name qw qx qy qz tx ty tz` line per pose, at the pose's original line
//! number, to [`parse_poses`], so every error (malformed line, non-finite
//! number, non-unit quaternion, duplicate name) names the file and the line
//! of the original file.

use std::collections::HashMap;
use std::path::Path;

use serde::Serialize;

use crate::error::read_text;
use crate::pose::{PoseFileKind, PoseSet, parse_poses};
use crate::{Error, Result};

/// Fields before the name on a COLMAP image line.
const COLMAP_FIELDS_BEFORE_NAME: usize = 9;
/// Fields on a kapture trajectory line.
const KAPTURE_TRAJECTORY_FIELDS: usize = 9;
/// Fields on a kapture `records_camera.txt` line.
const KAPTURE_RECORD_FIELDS: usize = 3;

/// Pose file formats the evaluation reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, schemars::JsonSchema)]
pub enum PoseFormat {
    /// `name qw qx qy qz tx ty tz`, world-to-camera.
    WorldToCamera,
    /// `name qw qx qy qz cx cy cz`, the camera centre instead of `t`.
    CameraCenter,
    /// COLMAP `images.txt`.
    Colmap,
    /// kapture `trajectories.txt` (names `timestamp/device_id` unless a
    /// records map is given to [`read_kapture_trajectories`]).
    Kapture,
}

/// Puts `text` at 1-based line `line` of `out`, padding with empty lines
/// (which [`parse_poses`] skips) so line numbers are preserved.
fn push_at(out: &mut Vec<String>, line: usize, text: String) {
    while out.len() + 1 < line {
        out.push(String::new());
    }
    out.push(text);
}

fn check_number(path: &Path, line: usize, what: &str, s: &str) -> Result<()> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(()),
        _ => Err(Error::line(
            path,
            line,
            format!("{what} '{s}' is not a finite number"),
        )),
    }
}

/// Parses COLMAP `images.txt` text; `path` names the source in errors.
pub fn parse_colmap_images(text: &str, path: &Path) -> Result<PoseSet> {
    let mut out = Vec::new();
    let mut lines = text.lines().enumerate();
    while let Some((i, raw)) = lines.next() {
        let line = i + 1;
        let l = raw.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = l.split_whitespace().collect();
        if f.len() <= COLMAP_FIELDS_BEFORE_NAME {
            return Err(Error::line(
                path,
                line,
                format!(
                    "expected 'IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME', got {} fields",
                    f.len()
                ),
            ));
        }
        if f.len() > COLMAP_FIELDS_BEFORE_NAME + 1 {
            return Err(Error::line(
                path,
                line,
                "image name contains whitespace (not supported)",
            ));
        }
        let field = |k: usize| f.get(k).copied().unwrap_or_default();
        for (k, what) in [(0, "IMAGE_ID"), (8, "CAMERA_ID")] {
            if field(k).parse::<u64>().is_err() {
                return Err(Error::line(
                    path,
                    line,
                    format!("{what} '{}' is not an integer", field(k)),
                ));
            }
        }
        for k in 1..COLMAP_FIELDS_BEFORE_NAME - 1 {
            check_number(path, line, "value", field(k))?;
        }
        let numbers: Vec<&str> = (1..COLMAP_FIELDS_BEFORE_NAME - 1).map(field).collect();
        push_at(
            &mut out,
            line,
            format!("{} {}", field(COLMAP_FIELDS_BEFORE_NAME), numbers.join(" ")),
        );
        // The POINTS2D line follows (possibly empty); its content is not used.
        let _ = lines.next();
    }
    parse_poses(&out.join("\n"), path, PoseFileKind::WorldToCamera)
}

/// Reads COLMAP `images.txt` (see [`parse_colmap_images`]).
pub fn read_colmap_images(path: &Path) -> Result<PoseSet> {
    parse_colmap_images(&read_text(path)?, path)
}

fn kapture_fields(l: &str) -> Vec<&str> {
    l.split(',').map(str::trim).collect()
}

/// Parses a kapture `records_camera.txt`: `(timestamp, device_id) -> image path`.
pub fn parse_kapture_records(text: &str, path: &Path) -> Result<HashMap<(String, String), String>> {
    let mut out = HashMap::new();
    for (i, raw) in text.lines().enumerate() {
        let l = raw.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let f = kapture_fields(l);
        let [ts, dev, img] = f.as_slice() else {
            return Err(Error::line(
                path,
                i + 1,
                format!(
                    "expected {KAPTURE_RECORD_FIELDS} fields 'timestamp, device_id, image_path', got {}",
                    f.len()
                ),
            ));
        };
        if out
            .insert(((*ts).to_string(), (*dev).to_string()), (*img).to_string())
            .is_some()
        {
            return Err(Error::line(
                path,
                i + 1,
                format!("duplicate record '{ts}, {dev}'"),
            ));
        }
    }
    Ok(out)
}

/// Reads a kapture `records_camera.txt` (see [`parse_kapture_records`]).
pub fn read_kapture_records(path: &Path) -> Result<HashMap<(String, String), String>> {
    parse_kapture_records(&read_text(path)?, path)
}

/// Parses kapture `trajectories.txt` text. With `records`, each pose is
/// named by its image path and a pose without a record is an error.
pub fn parse_kapture_trajectories(
    text: &str,
    path: &Path,
    records: Option<&HashMap<(String, String), String>>,
) -> Result<PoseSet> {
    let mut out = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let l = raw.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let f = kapture_fields(l);
        if f.len() != KAPTURE_TRAJECTORY_FIELDS {
            return Err(Error::line(
                path,
                line,
                format!(
                    "expected 'timestamp, device_id, qw, qx, qy, qz, tx, ty, tz', got {} fields",
                    f.len()
                ),
            ));
        }
        let field = |k: usize| f.get(k).copied().unwrap_or_default();
        let (ts, dev) = (field(0), field(1));
        if ts.parse::<u64>().is_err() {
            return Err(Error::line(
                path,
                line,
                format!("timestamp '{ts}' is not an integer"),
            ));
        }
        if dev.is_empty() || dev.contains(char::is_whitespace) {
            return Err(Error::line(
                path,
                line,
                format!("device_id '{dev}' is empty or contains whitespace"),
            ));
        }
        for k in 2..KAPTURE_TRAJECTORY_FIELDS {
            check_number(path, line, "value", field(k))?;
        }
        let name = match records {
            Some(map) => {
                let img = map.get(&(ts.to_string(), dev.to_string())).ok_or_else(|| {
                    Error::line(path, line, format!("no camera record for '{ts}, {dev}'"))
                })?;
                if img.is_empty() || img.contains(char::is_whitespace) {
                    return Err(Error::line(
                        path,
                        line,
                        format!("image path '{img}' is empty or contains whitespace"),
                    ));
                }
                img.clone()
            }
            None => format!("{ts}/{dev}"),
        };
        let numbers: Vec<&str> = (2..KAPTURE_TRAJECTORY_FIELDS).map(field).collect();
        push_at(&mut out, line, format!("{name} {}", numbers.join(" ")));
    }
    parse_poses(&out.join("\n"), path, PoseFileKind::WorldToCamera)
}

/// Reads kapture `trajectories.txt` (see [`parse_kapture_trajectories`]).
pub fn read_kapture_trajectories(
    path: &Path,
    records: Option<&HashMap<(String, String), String>>,
) -> Result<PoseSet> {
    parse_kapture_trajectories(&read_text(path)?, path, records)
}

/// Reads a pose file of any [`PoseFormat`] (kapture without records).
pub fn read_pose_file(path: &Path, format: PoseFormat) -> Result<PoseSet> {
    match format {
        PoseFormat::WorldToCamera => crate::pose::read_poses(path, PoseFileKind::WorldToCamera),
        PoseFormat::CameraCenter => crate::pose::read_poses(path, PoseFileKind::CameraCenter),
        PoseFormat::Colmap => read_colmap_images(path),
        PoseFormat::Kapture => read_kapture_trajectories(path, None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use skyloc_core::pose::{Pose, Quat};

    const COLMAP: &str = "# Image list with two lines of data per image:\n\
#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n\
#   POINTS2D[] as (X, Y, POINT3D_ID)\n\
# Number of images: 2, mean observations per image: 1\n\
1 0.8660254037844387 0 0 0.5 1 2 3 1 a.jpg\n\
10.5 20.5 -1 11.0 12.0 7\n\
2 1 0 0 0 -1 0 4 1 b.jpg\n\
\n";

    #[test]
    fn colmap_images_txt() {
        let p = Path::new("images.txt");
        let s = parse_colmap_images(COLMAP, p).unwrap();
        assert_eq!(s.len(), 2);
        let a = s.get("a.jpg").unwrap();
        assert_eq!(a.line, 5);
        let q = Quat::from_axis_and_angle([0.0, 0.0, 1.0], 60f64.to_radians()).unwrap();
        let expect = Pose::new(q, [1.0, 2.0, 3.0]);
        assert!(crate::pose::position_error(&a.pose, &expect) < 1e-12);
        assert!(crate::pose::rotation_error_deg(&a.pose, &expect) < 1e-6);
        let b = s.get("b.jpg").unwrap();
        assert_eq!(b.line, 7);
        // identity rotation: C = -t
        let c = b.pose.camera_center();
        assert!((c[0] - 1.0).abs() < 1e-12 && (c[2] + 4.0).abs() < 1e-12);
        // An empty POINTS2D line must not shift the pairing.
        let empty_points = "1 1 0 0 0 0 0 0 1 a.jpg\n\n2 1 0 0 0 0 0 1 1 b.jpg\n\n";
        let s = parse_colmap_images(empty_points, p).unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!(s.get("b.jpg").unwrap().line, 3);
    }

    #[test]
    fn colmap_errors_name_the_line() {
        let p = Path::new("images.txt");
        let bad_q = "1 1 0 0 0 0 0 0 1 a.jpg\n\n2 0.9 0 0 0 0 0 1 1 b.jpg\n\n";
        let e = parse_colmap_images(bad_q, p).unwrap_err().to_string();
        assert!(e.starts_with("images.txt:3:") && e.contains("norm"), "{e}");
        let short = "# c\n1 1 0 0 0 0 0 0 a.jpg\n";
        let e = parse_colmap_images(short, p).unwrap_err().to_string();
        assert!(e.starts_with("images.txt:2:"), "{e}");
        let nan = "1 1 0 0 0 nan 0 0 1 a.jpg\n\n";
        let e = parse_colmap_images(nan, p).unwrap_err().to_string();
        assert!(e.starts_with("images.txt:1:") && e.contains("nan"), "{e}");
        let dup = "1 1 0 0 0 0 0 0 1 a.jpg\n\n2 1 0 0 0 0 0 1 1 a.jpg\n\n";
        let e = parse_colmap_images(dup, p).unwrap_err().to_string();
        assert!(
            e.starts_with("images.txt:3:") && e.contains("duplicate"),
            "{e}"
        );
    }

    #[test]
    fn kapture_trajectories() {
        let p = Path::new("trajectories.txt");
        let text = "# kapture format: 1.1\n# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz\n\
0, cam0, 1, 0, 0, 0, 1, 2, 3\n\
1, cam0, 0.7071067811865476, 0.7071067811865476, 0, 0, 0, 0, 0\n";
        let s = parse_kapture_trajectories(text, p, None).unwrap();
        assert_eq!(s.len(), 2);
        let a = s.get("0/cam0").unwrap();
        assert_eq!(a.line, 3);
        let c = a.pose.camera_center();
        assert!((c[0] + 1.0).abs() < 1e-12 && (c[1] + 2.0).abs() < 1e-12);
        let b = s.get("1/cam0").unwrap();
        assert!((b.pose.rotation.angle().to_degrees() - 90.0).abs() < 1e-9);
        // With records: names are image paths.
        let rec = parse_kapture_records(
            "# timestamp, device_id, image_path\n0, cam0, seq/a.jpg\n1, cam0, seq/b.jpg\n",
            Path::new("records_camera.txt"),
        )
        .unwrap();
        let s = parse_kapture_trajectories(text, p, Some(&rec)).unwrap();
        assert!(s.get("seq/b.jpg").is_some() && s.get("1/cam0").is_none());
        // Errors name the line.
        let e = parse_kapture_trajectories("0, cam0, 1, 0, 0, 0, 1, 2\n", p, None)
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("trajectories.txt:1:"), "{e}");
        let e = parse_kapture_trajectories("\n\n0, cam0, 2, 0, 0, 0, 1, 2, 3\n", p, None)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("trajectories.txt:3:") && e.contains("norm"),
            "{e}"
        );
        let e = parse_kapture_trajectories("5, cam0, 1, 0, 0, 0, 1, 2, 3\n", p, Some(&rec))
            .unwrap_err()
            .to_string();
        assert!(e.contains("no camera record"), "{e}");
    }
}

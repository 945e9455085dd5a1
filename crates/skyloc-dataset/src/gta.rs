//! GTA-UAV frames (`spec-dataset.md` §1) and the pair-file JSON (§5), and
//! the re-pairing of published GTA-UAV files with other thresholds / zooms.
//!
//! Frames: game `(gx, gy)` → satellite pixels `sx = 1.8206 gx + 7539.39`,
//! `sy = -1.8220 gy + 15287.16` (24576 px mosaic, y down) → loc "metres"
//! `loc = 0.45 * sate_px` (0.45 is not 1 / 1.8206; kept exactly).

use crate::error::Warning;
use crate::footprint::{gta_footprint_corners, gta_published_input};
use crate::pairing::{FramePairs, PairParams, pair_frame};
use crate::tiles::{GTA_LOC_PER_PX, TileIndex};
use crate::{Error, Result};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use skyloc_core::polygon::Polygon;
use std::collections::BTreeMap;
use std::path::Path;

/// `sx = GAME_TO_SATE_KX * gx + GAME_TO_SATE_BX`.
pub const GAME_TO_SATE_KX: f64 = 1.8206;
/// See [`GAME_TO_SATE_KX`].
pub const GAME_TO_SATE_BX: f64 = 7539.39;
/// `sy = GAME_TO_SATE_KY * gy + GAME_TO_SATE_BY`.
pub const GAME_TO_SATE_KY: f64 = -1.8220;
/// See [`GAME_TO_SATE_KY`].
pub const GAME_TO_SATE_BY: f64 = 15287.16;
/// Side of the GTA-UAV satellite mosaic, pixels.
pub const GTA_SATE_LENGTH_PX: usize = 24576;
/// The published zoom levels.
pub use crate::tiles::GTA_ZOOMS;

/// Satellite pixel of a game position.
pub fn sate_px_from_game(g: [f64; 2]) -> [f64; 2] {
    [
        GAME_TO_SATE_KX * g[0] + GAME_TO_SATE_BX,
        GAME_TO_SATE_KY * g[1] + GAME_TO_SATE_BY,
    ]
}

/// Game position of a satellite pixel (inverse of [`sate_px_from_game`]).
pub fn game_from_sate_px(s: [f64; 2]) -> [f64; 2] {
    [
        (s[0] - GAME_TO_SATE_BX) / GAME_TO_SATE_KX,
        (s[1] - GAME_TO_SATE_BY) / GAME_TO_SATE_KY,
    ]
}

/// Loc "metres" of a satellite pixel: `0.45 * px`.
pub fn loc_from_sate_px(s: [f64; 2]) -> [f64; 2] {
    [GTA_LOC_PER_PX * s[0], GTA_LOC_PER_PX * s[1]]
}

/// Satellite pixel of a loc (inverse of [`loc_from_sate_px`]).
pub fn sate_px_from_loc(l: [f64; 2]) -> [f64; 2] {
    [l[0] / GTA_LOC_PER_PX, l[1] / GTA_LOC_PER_PX]
}

pub use crate::footprint::DroneMetadata;

fn is_none<T>(v: &Option<T>) -> bool {
    v.is_none()
}

/// One object of a GTA-UAV / GTA-UAV-MM pair file. Field names are the
/// reference's exactly; unknown fields are kept in `extra` and written back
/// (sorted by name, after the known ones).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairRecord {
    /// Folder of the drone image.
    pub drone_img_dir: String,
    /// File name of the drone image.
    pub drone_img_name: String,
    /// Drone location `[x, y]` in the loc frame (GTA-UAV: the mean of the 4
    /// footprint corners, not the camera position).
    pub drone_loc_x_y: [f64; 2],
    /// Folder of the satellite tiles.
    pub sate_img_dir: String,
    /// Positive tiles.
    pub pair_pos_sate_img_list: Vec<String>,
    /// Their IoUs.
    pub pair_pos_sate_weight_list: Vec<f64>,
    /// Their centres (loc frame).
    pub pair_pos_sate_loc_x_y_list: Vec<[f64; 2]>,
    /// Positive and semi-positive tiles.
    pub pair_pos_semipos_sate_img_list: Vec<String>,
    /// Their IoUs.
    pub pair_pos_semipos_sate_weight_list: Vec<f64>,
    /// Their centres (loc frame).
    pub pair_pos_semipos_sate_loc_x_y_list: Vec<[f64; 2]>,
    /// Camera / drone attitude and height.
    #[serde(default, skip_serializing_if = "is_none")]
    pub drone_metadata: Option<DroneMetadata>,
    /// Multimodal: folder of the per-frame point clouds.
    #[serde(default, skip_serializing_if = "is_none")]
    pub drone_lidar_dir: Option<String>,
    /// Multimodal: the frame's `.ply`.
    #[serde(default, skip_serializing_if = "is_none")]
    pub drone_lidar_name: Option<String>,
    /// Multimodal: folder of the depth maps.
    #[serde(default, skip_serializing_if = "is_none")]
    pub drone_depth_dir: Option<String>,
    /// Multimodal: the frame's depth `.png`.
    #[serde(default, skip_serializing_if = "is_none")]
    pub drone_depth_name: Option<String>,
    /// Multimodal: text description (`""` when absent; multimodal writers
    /// should set `Some("")` rather than `None`).
    #[serde(default, skip_serializing_if = "is_none")]
    pub drone_img_desc: Option<String>,
    /// Fields not listed above, kept as read.
    #[serde(flatten)]
    pub extra: BTreeMap<String, serde_json::Value>,
}

/// One object of a UAV-VisLoc pair file (`*_lat_lon` instead of `*_x_y`;
/// locations are `[lat, lon]` as the reference writes them).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VislocPairRecord {
    /// Folder of the drone image.
    pub drone_img_dir: String,
    /// File name of the drone image.
    pub drone_img_name: String,
    /// Drone location `[lat, lon]`.
    pub drone_loc_lat_lon: [f64; 2],
    /// Folder of the satellite tiles.
    pub sate_img_dir: String,
    /// Positive tiles.
    pub pair_pos_sate_img_list: Vec<String>,
    /// Their IoUs.
    pub pair_pos_sate_weight_list: Vec<f64>,
    /// Their centres `[lat, lon]`.
    pub pair_pos_sate_loc_lat_lon_list: Vec<[f64; 2]>,
    /// Positive and semi-positive tiles.
    pub pair_pos_semipos_sate_img_list: Vec<String>,
    /// Their IoUs.
    pub pair_pos_semipos_sate_weight_list: Vec<f64>,
    /// Their centres `[lat, lon]`.
    pub pair_pos_semipos_sate_loc_lat_lon_list: Vec<[f64; 2]>,
    /// Fields not listed above (multimodal additions, metadata), as read.
    #[serde(flatten)]
    pub extra: BTreeMap<String, serde_json::Value>,
}

/// Every `*_list` of a record must have matching lengths.
trait Lists {
    fn check(&self) -> std::result::Result<(), String>;
}

fn same_len(name: &str, a: usize, b: usize, c: usize) -> std::result::Result<(), String> {
    if a == b && b == c {
        Ok(())
    } else {
        Err(format!(
            "{name} img / weight / loc lists have different lengths ({a}, {b}, {c})"
        ))
    }
}

impl Lists for PairRecord {
    fn check(&self) -> std::result::Result<(), String> {
        same_len(
            "pair_pos_sate",
            self.pair_pos_sate_img_list.len(),
            self.pair_pos_sate_weight_list.len(),
            self.pair_pos_sate_loc_x_y_list.len(),
        )?;
        same_len(
            "pair_pos_semipos_sate",
            self.pair_pos_semipos_sate_img_list.len(),
            self.pair_pos_semipos_sate_weight_list.len(),
            self.pair_pos_semipos_sate_loc_x_y_list.len(),
        )
    }
}

impl Lists for VislocPairRecord {
    fn check(&self) -> std::result::Result<(), String> {
        same_len(
            "pair_pos_sate",
            self.pair_pos_sate_img_list.len(),
            self.pair_pos_sate_weight_list.len(),
            self.pair_pos_sate_loc_lat_lon_list.len(),
        )?;
        same_len(
            "pair_pos_semipos_sate",
            self.pair_pos_semipos_sate_img_list.len(),
            self.pair_pos_semipos_sate_weight_list.len(),
            self.pair_pos_semipos_sate_loc_lat_lon_list.len(),
        )
    }
}

fn read_list<T: DeserializeOwned + Lists>(path: &Path) -> Result<Vec<T>> {
    let text = skyloc_core::fsutil::read_text(path)?;
    let values: Vec<serde_json::Value> = serde_json::from_str(&text)
        .map_err(|e| Error::input(path, format!("not a JSON list of pair records: {e}")))?;
    let mut out = Vec::with_capacity(values.len());
    for (i, v) in values.into_iter().enumerate() {
        let name = v
            .get("drone_img_name")
            .and_then(|n| n.as_str())
            .map(|s| format!(" ({s})"))
            .unwrap_or_default();
        let rec: T = serde_json::from_value(v)
            .map_err(|e| Error::input(path, format!("record {i}{name}: {e}")))?;
        rec.check()
            .map_err(|e| Error::input(path, format!("record {i}{name}: {e}")))?;
        out.push(rec);
    }
    Ok(out)
}

fn write_list<T: Serialize>(path: &Path, records: &[T]) -> Result<()> {
    let mut bytes = Vec::new();
    let fmt = serde_json::ser::PrettyFormatter::with_indent(b"    ");
    let mut ser = serde_json::Serializer::with_formatter(&mut bytes, fmt);
    records
        .serialize(&mut ser)
        .map_err(|e| Error::input(path, format!("cannot serialise pair records: {e}")))?;
    bytes.push(b'\n');
    skyloc_core::fsutil::write_bytes_atomic(path, &bytes)?;
    Ok(())
}

/// Read a GTA-UAV pair file. Errors name the file and the record index
/// (and image name) of a malformed record.
pub fn read_pairs(path: &Path) -> Result<Vec<PairRecord>> {
    read_list(path)
}

/// Write a GTA-UAV pair file atomically: a JSON list, 4-space indent,
/// fields in the reference order, floats in shortest round-trip form
/// (deterministic).
pub fn write_pairs(path: &Path, records: &[PairRecord]) -> Result<()> {
    write_list(path, records)
}

/// Read a UAV-VisLoc pair file (errors as [`read_pairs`]).
pub fn read_visloc_pairs(path: &Path) -> Result<Vec<VislocPairRecord>> {
    read_list(path)
}

/// Write a UAV-VisLoc pair file (as [`write_pairs`]).
pub fn write_visloc_pairs(path: &Path, records: &[VislocPairRecord]) -> Result<()> {
    write_list(path, records)
}

impl PairRecord {
    /// Replace the six pair lists with `pairs` (names, IoUs and tile
    /// centres in the loc frame from `index`).
    pub fn set_pairs(&mut self, pairs: &FramePairs, index: &TileIndex) {
        let fill = |list: &[crate::pairing::TilePair]| {
            let mut names = Vec::with_capacity(list.len());
            let mut weights = Vec::with_capacity(list.len());
            let mut locs = Vec::with_capacity(list.len());
            for p in list {
                if let Some(t) = index.tiles.get(p.tile) {
                    names.push(t.name.clone());
                    weights.push(p.iou);
                    locs.push(t.center_loc);
                }
            }
            (names, weights, locs)
        };
        let (a, b, c) = fill(&pairs.positives);
        self.pair_pos_sate_img_list = a;
        self.pair_pos_sate_weight_list = b;
        self.pair_pos_sate_loc_x_y_list = c;
        let (a, b, c) = fill(&pairs.pos_semipos(index));
        self.pair_pos_semipos_sate_img_list = a;
        self.pair_pos_semipos_sate_weight_list = b;
        self.pair_pos_semipos_sate_loc_x_y_list = c;
    }
}

/// Parameters of [`repair_published`].
#[derive(Debug, Clone, PartialEq)]
pub struct RepairParams {
    /// Thresholds, candidates and zooms of the new pairing.
    pub pair: PairParams,
}

impl Default for RepairParams {
    fn default() -> Self {
        Self {
            pair: PairParams {
                zooms: Some(GTA_ZOOMS.to_vec()),
                ..PairParams::default()
            },
        }
    }
}

/// The published footprint of a record (satellite px) and the camera
/// position (satellite px), recovered from `drone_loc_x_y` and
/// `drone_metadata`.
///
/// The stored location is the mean of the 4 footprint corners (loc frame).
/// The formula's corner offsets from the camera depend only on the angles
/// and height, so the camera is the stored mean (converted to the game
/// frame) minus the mean offset; the footprint is then recomputed in the
/// game frame and converted to satellite pixels, as the reference does.
pub fn published_footprint(record: &PairRecord) -> Result<(Polygon, [f64; 2])> {
    let Some(meta) = record.drone_metadata else {
        return Err(Error::params(format!(
            "{}: no drone_metadata, cannot recompute the footprint",
            record.drone_img_name
        )));
    };
    let offsets = gta_footprint_corners(&gta_published_input(&meta, 0.0, 0.0))?;
    let mean = [
        offsets.iter().map(|p| p[0]).sum::<f64>() / 4.0,
        offsets.iter().map(|p| p[1]).sum::<f64>() / 4.0,
    ];
    let g_mean = game_from_sate_px(sate_px_from_loc(record.drone_loc_x_y));
    let cam = [g_mean[0] - mean[0], g_mean[1] - mean[1]];
    let corners: Vec<[f64; 2]> = offsets
        .iter()
        .map(|o| sate_px_from_game([cam[0] + o[0], cam[1] + o[1]]))
        .collect();
    Ok((Polygon::convex_hull(&corners), sate_px_from_game(cam)))
}

/// Re-pair published GTA-UAV records with other thresholds / zooms against
/// `tile_index` (e.g. [`TileIndex::gta_layout`]`(24576, zooms, ..)`, or a
/// cut index; its map frame must be satellite pixels).
///
/// Records without `drone_metadata`, with a degenerate footprint, or with
/// no tile above the semi-positive threshold are left out with a
/// [`Warning`]; records with only semi-positives are kept. `drone_loc_x_y`
/// and every other field is kept as read.
pub fn repair_published(
    records: &[PairRecord],
    params: &RepairParams,
    tile_index: &TileIndex,
) -> Result<(Vec<PairRecord>, Vec<Warning>)> {
    params.pair.validate()?;
    let mut out = Vec::with_capacity(records.len());
    let mut warnings = Vec::new();
    for r in records {
        let warn = |m: String| Warning {
            frame: r.drone_img_name.clone(),
            stage: "pairing".into(),
            message: m,
        };
        let (fp, cam) = match published_footprint(r) {
            Ok(v) => v,
            Err(e) => {
                warnings.push(warn(e.to_string()));
                continue;
            }
        };
        let pairs = match pair_frame(&fp, cam, tile_index, &params.pair) {
            Ok(p) => p,
            Err(e) => {
                warnings.push(warn(e.to_string()));
                continue;
            }
        };
        if pairs.is_dropped() {
            warnings.push(warn(format!(
                "no tile above IoU {}: frame dropped",
                params.pair.semi_iou
            )));
            continue;
        }
        let mut rec = r.clone();
        rec.set_pairs(&pairs, tile_index);
        out.push(rec);
    }
    Ok((out, warnings))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::footprint::{GtaFootprintInput, gta_footprint};
    use crate::pairing::Candidates;

    fn meta() -> DroneMetadata {
        DroneMetadata {
            height: 290.0,
            drone_roll: 0.5,
            drone_pitch: -1.0,
            drone_yaw: 30.0,
            cam_roll: -70.0,
            cam_pitch: 3.0,
            cam_yaw: 25.0,
        }
    }

    fn record(name: &str, loc: [f64; 2]) -> PairRecord {
        PairRecord {
            drone_img_dir: "drone/images".into(),
            drone_img_name: name.into(),
            drone_loc_x_y: loc,
            sate_img_dir: "satellite".into(),
            pair_pos_sate_img_list: vec![],
            pair_pos_sate_weight_list: vec![],
            pair_pos_sate_loc_x_y_list: vec![],
            pair_pos_semipos_sate_img_list: vec![],
            pair_pos_semipos_sate_weight_list: vec![],
            pair_pos_semipos_sate_loc_x_y_list: vec![],
            drone_metadata: Some(meta()),
            drone_lidar_dir: None,
            drone_lidar_name: None,
            drone_depth_dir: None,
            drone_depth_name: None,
            drone_img_desc: None,
            extra: BTreeMap::new(),
        }
    }

    #[test]
    fn frames_by_hand() {
        assert_eq!(sate_px_from_game([0.0, 0.0]), [7539.39, 15287.16]);
        let s = sate_px_from_game([100.0, 200.0]);
        assert!((s[0] - (182.06 + 7539.39)).abs() < 1e-9);
        assert!((s[1] - (-364.4 + 15287.16)).abs() < 1e-9);
        let g = game_from_sate_px(s);
        assert!((g[0] - 100.0).abs() < 1e-9 && (g[1] - 200.0).abs() < 1e-9);
        assert_eq!(loc_from_sate_px([7500.0, 100.0]), [3375.0, 45.0]);
        assert_eq!(sate_px_from_loc([3375.0, 45.0]), [7500.0, 100.0]);
    }

    #[test]
    fn json_round_trip_and_field_names() {
        let mut r = record("200_0001_0000000001.png", [1000.5, 2000.25]);
        r.pair_pos_sate_img_list = vec!["5_0_3_4.png".into()];
        r.pair_pos_sate_weight_list = vec![0.5];
        r.pair_pos_sate_loc_x_y_list = vec![[1.0, 2.0]];
        r.drone_lidar_dir = Some("lidar".into());
        r.drone_lidar_name = Some("x.ply".into());
        r.drone_img_desc = Some(String::new());
        r.extra.insert("h".into(), serde_json::json!(200));
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("same-area-drone2sate-train.json");
        write_pairs(&p, std::slice::from_ref(&r)).unwrap();
        let text = skyloc_core::fsutil::read_regular_to_string(&p).unwrap();
        for key in [
            "\"drone_img_dir\"",
            "\"drone_img_name\"",
            "\"drone_loc_x_y\"",
            "\"sate_img_dir\"",
            "\"pair_pos_sate_img_list\"",
            "\"pair_pos_sate_weight_list\"",
            "\"pair_pos_sate_loc_x_y_list\"",
            "\"pair_pos_semipos_sate_img_list\"",
            "\"pair_pos_semipos_sate_weight_list\"",
            "\"pair_pos_semipos_sate_loc_x_y_list\"",
            "\"drone_metadata\"",
            "\"cam_roll\"",
            "\"drone_lidar_dir\"",
            "\"drone_lidar_name\"",
            "\"drone_img_desc\"",
            "\"h\"",
        ] {
            assert!(text.contains(key), "{key} missing");
        }
        assert!(!text.contains("drone_depth_dir"));
        let back = read_pairs(&p).unwrap();
        assert_eq!(back, vec![r.clone()]);
        // Deterministic bytes.
        write_pairs(&p, &back).unwrap();
        assert_eq!(
            skyloc_core::fsutil::read_regular_to_string(&p).unwrap(),
            text
        );
    }

    #[test]
    fn malformed_records_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.json");
        let good = serde_json::to_value(record("a.png", [1.0, 2.0])).unwrap();
        let mut bad = good.clone();
        bad["drone_loc_x_y"] = serde_json::json!("oops");
        bad["drone_img_name"] = serde_json::json!("b.png");
        std::fs::write(&p, serde_json::to_string(&vec![good.clone(), bad]).unwrap()).unwrap();
        let e = read_pairs(&p).unwrap_err().to_string();
        assert!(
            e.contains("bad.json") && e.contains("record 1") && e.contains("b.png"),
            "{e}"
        );
        let mut short = good.clone();
        short["pair_pos_sate_weight_list"] = serde_json::json!([0.5]);
        std::fs::write(&p, serde_json::to_string(&vec![short]).unwrap()).unwrap();
        let e = read_pairs(&p).unwrap_err().to_string();
        assert!(e.contains("record 0") && e.contains("lengths"), "{e}");
        std::fs::write(&p, "{}").unwrap();
        assert!(read_pairs(&p).unwrap_err().to_string().contains("bad.json"));
        assert!(read_pairs(&dir.path().join("missing.json")).is_err());
    }

    #[test]
    fn visloc_round_trip() {
        let r = VislocPairRecord {
            drone_img_dir: "d".into(),
            drone_img_name: "01_0001.JPG".into(),
            drone_loc_lat_lon: [29.7, 115.9],
            sate_img_dir: "s".into(),
            pair_pos_sate_img_list: vec!["01_6_001_002.png".into()],
            pair_pos_sate_weight_list: vec![0.4],
            pair_pos_sate_loc_lat_lon_list: vec![[29.7, 115.9]],
            pair_pos_semipos_sate_img_list: vec![],
            pair_pos_semipos_sate_weight_list: vec![],
            pair_pos_semipos_sate_loc_lat_lon_list: vec![],
            extra: BTreeMap::new(),
        };
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("v.json");
        write_visloc_pairs(&p, std::slice::from_ref(&r)).unwrap();
        assert!(
            skyloc_core::fsutil::read_regular_to_string(&p)
                .unwrap()
                .contains("pair_pos_sate_loc_lat_lon_list")
        );
        assert_eq!(read_visloc_pairs(&p).unwrap(), vec![r]);
    }

    #[test]
    fn camera_recovered_from_footprint_mean() {
        // Simulate the reference: camera at game (300, -200); footprint by
        // the formula with h = height + 10; loc = 0.45 * mean(sate corners).
        let m = meta();
        let cam_g = [300.0, -200.0];
        let inp = GtaFootprintInput {
            cx: cam_g[0],
            cy: cam_g[1],
            ..gta_published_input(&m, 0.0, 0.0)
        };
        let corners = gta_footprint_corners(&inp).unwrap();
        let sate: Vec<[f64; 2]> = corners.iter().map(|&c| sate_px_from_game(c)).collect();
        let mean = [
            sate.iter().map(|p| p[0]).sum::<f64>() / 4.0,
            sate.iter().map(|p| p[1]).sum::<f64>() / 4.0,
        ];
        let r = record("x.png", loc_from_sate_px(mean));
        let (fp, cam) = published_footprint(&r).unwrap();
        let cam_s = sate_px_from_game(cam_g);
        assert!((cam[0] - cam_s[0]).abs() < 1e-6 && (cam[1] - cam_s[1]).abs() < 1e-6);
        let direct = gta_footprint(&inp)
            .unwrap()
            .map(sate_px_from_game)
            .normalized();
        assert!(skyloc_core::polygon::iou(&fp, &direct) > 1.0 - 1e-9);
        // The mean is not the camera for a tilted view.
        assert!((mean[0] - cam_s[0]).abs() + (mean[1] - cam_s[1]).abs() > 10.0);
    }

    #[test]
    fn repair_with_other_thresholds() {
        let idx = TileIndex::gta_layout(GTA_SATE_LENGTH_PX, &[5, 6], false).unwrap();
        let mut recs = vec![record("a.png", [5000.0, 5000.0])];
        let mut no_meta = record("b.png", [5000.0, 5000.0]);
        no_meta.drone_metadata = None;
        recs.push(no_meta);
        recs.push(record("far.png", [1e7, 1e7]));
        let params = RepairParams {
            pair: PairParams {
                zooms: Some(vec![5, 6]),
                candidates: Candidates::SpatialIndex,
                ..PairParams::default()
            },
        };
        let (out, warns) = repair_published(&recs, &params, &idx).unwrap();
        assert_eq!(out.len(), 1);
        assert_eq!(warns.len(), 2);
        assert_eq!(warns[0].frame, "b.png");
        assert!(warns[1].message.contains("dropped"));
        let o = &out[0];
        assert_eq!(o.drone_loc_x_y, [5000.0, 5000.0]);
        assert!(!o.pair_pos_semipos_sate_img_list.is_empty());
        for (w, n) in o
            .pair_pos_semipos_sate_weight_list
            .iter()
            .zip(&o.pair_pos_semipos_sate_img_list)
        {
            assert!(*w > 0.14, "{n} {w}");
        }
        // Positives are a subset of pos_semipos, with weights > 0.39.
        for (n, w) in o
            .pair_pos_sate_img_list
            .iter()
            .zip(&o.pair_pos_sate_weight_list)
        {
            assert!(*w > 0.39 && o.pair_pos_semipos_sate_img_list.contains(n));
        }
        // Zoom-5 names come before zoom-6 ones.
        let first6 = o
            .pair_pos_semipos_sate_img_list
            .iter()
            .position(|n| n.starts_with("6_"));
        if let Some(k) = first6 {
            assert!(
                o.pair_pos_semipos_sate_img_list[k..]
                    .iter()
                    .all(|n| n.starts_with("6_"))
            );
        }
        // Loc of a tile: 0.45 * tile_px * (x + 0.5, y + 0.5).
        let name = &o.pair_pos_semipos_sate_img_list[0];
        let parts: Vec<u32> = name
            .trim_end_matches(".png")
            .split('_')
            .map(|s| s.parse().unwrap())
            .collect();
        let tile_px = 24576.0 / f64::from(1u32 << parts[0]);
        let loc = o.pair_pos_semipos_sate_loc_x_y_list[0];
        assert!((loc[0] - 0.45 * tile_px * (f64::from(parts[2]) + 0.5)).abs() < 1e-9);
        assert!((loc[1] - 0.45 * tile_px * (f64::from(parts[3]) + 0.5)).abs() < 1e-9);
    }
}

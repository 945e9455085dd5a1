//! End-to-end dataset builds: a simulated flight through the whole
//! pipeline (determinism, resume, shards, bad input) and the real Brighton
//! survey.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use skyloc_core::flight::Flight;
use skyloc_dataset::build::{self, BuildInput, BuildParams, Progress, Shard};
use skyloc_dataset::gta;
use skyloc_sim::output::{FlightParams, MapExportParams, write_flight};
use skyloc_sim::procedural::{ProceduralParams, ProceduralScene};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn quiet(_: Progress<'_>) {}

/// A small procedural flight (written once per test into a tempdir).
fn sim_flight(dir: &Path, frames: usize) -> PathBuf {
    let scene = ProceduralScene::new(ProceduralParams {
        seed: 3,
        size_m: [600.0, 600.0],
        gsd: 1.0,
        ..ProceduralParams::default()
    })
    .unwrap();
    let mut params = FlightParams::standard().unwrap();
    params.camera = skyloc_core::camera::Intrinsics::from_fov(128, 96, 60.0).unwrap();
    params.variants.clear();
    params.map = Some(MapExportParams {
        gsd: None,
        tile_px: 256,
    });
    let traj = skyloc_sim::trajectory::random_views(
        &scene,
        &params.camera,
        &skyloc_sim::trajectory::RandomViewParams {
            n_frames: frames,
            seed: 5,
            altitude_agl_range: [80.0, 150.0],
            ..skyloc_sim::trajectory::RandomViewParams::default()
        },
    )
    .unwrap();
    let folder = dir.join("flight");
    write_flight(
        &scene,
        &traj,
        &params,
        &folder,
        serde_json::Value::Null,
        &|_, _| {},
    )
    .unwrap();
    folder
}

fn small_params() -> BuildParams {
    let mut p = BuildParams::default();
    p.tiles.scheme = skyloc_dataset::tiles::TileScheme::Gta {
        zooms: vec![1, 2, 3],
    };
    if let Some(c) = p.cloud.as_mut() {
        c.sample.n = 256;
    }
    p
}

/// Every file under `dir` (relative path -> bytes), excluding the state.
fn snapshot(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    fn walk(root: &Path, d: &Path, out: &mut BTreeMap<String, Vec<u8>>) {
        for e in std::fs::read_dir(d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                let rel = p.strip_prefix(root).unwrap().to_string_lossy().into_owned();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out.retain(|k, _| !k.starts_with(".skyloc"));
    out
}

/// Asserts two snapshots are equal, naming the files that differ.
fn assert_same(a: &BTreeMap<String, Vec<u8>>, b: &BTreeMap<String, Vec<u8>>, what: &str) {
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    let differ: Vec<&&String> = keys.iter().filter(|k| a.get(**k) != b.get(**k)).collect();
    assert!(differ.is_empty(), "{what}: files differ: {differ:?}");
}

#[test]
fn simulated_flight_builds_a_gta_dataset_deterministically() {
    let tmp = tempfile::tempdir().unwrap();
    let folder = sim_flight(tmp.path(), 12);
    let input = BuildInput::open(&folder).unwrap();
    let params = small_params();
    let out1 = tmp.path().join("ds1");
    let report = build::build(&input, &out1, &params, &quiet).unwrap();
    let c = &report.counts;
    assert_eq!(c.frames_in, 12);
    assert!(c.frames_paired >= 8, "{c:?}");
    assert!(c.queries >= 1 && c.positive_pairs >= 1, "{c:?}");
    assert!(c.clouds >= c.frames_paired, "{c:?}");
    assert!(c.depth_maps >= c.frames_paired, "{c:?}");
    // The pair files are GTA-UAV JSON the reference reads.
    let train = gta::read_pairs(&out1.join("same-area-drone2sate-train.json")).unwrap();
    let test = gta::read_pairs(&out1.join("same-area-drone2sate-test.json")).unwrap();
    assert_eq!(train.len() + test.len(), c.frames_paired);
    for r in train.iter().chain(&test) {
        assert!(
            out1.join(&r.drone_img_dir)
                .join(&r.drone_img_name)
                .is_file()
        );
        for (name, w) in r
            .pair_pos_sate_img_list
            .iter()
            .zip(&r.pair_pos_sate_weight_list)
        {
            assert!(*w > 0.39);
            assert!(out1.join(&r.sate_img_dir).join(name).is_file(), "{name}");
        }
        for w in &r.pair_pos_semipos_sate_weight_list {
            assert!(*w > 0.14);
        }
        let lidar = r.drone_lidar_name.as_ref().unwrap();
        let cloud = skyloc_core::pointcloud::read(
            &out1.join(r.drone_lidar_dir.as_ref().unwrap()).join(lidar),
        )
        .unwrap();
        assert_eq!(cloud.len(), 256);
        assert!(r.drone_img_desc.as_ref().is_some_and(|d| !d.is_empty()));
    }
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out1.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["format"], "skyloc-dataset");
    assert_eq!(manifest["counts"]["frames_in"], 12);

    // Same inputs, same bytes.
    let out2 = tmp.path().join("ds2");
    build::build(&input, &out2, &params, &quiet).unwrap();
    assert_same(&snapshot(&out1), &snapshot(&out2), "rebuild");

    // Resume: a second run reuses every processed frame.
    let again = build::build(&input, &out1, &params, &quiet).unwrap();
    assert!(
        again.frames_reused >= c.frames_paired,
        "{}",
        again.frames_reused
    );
    assert_same(&snapshot(&out1), &snapshot(&out2), "resume");

    // Two shards and a merge give the same dataset.
    let out3 = tmp.path().join("ds3");
    for i in 0..2 {
        build::work(&input, &out3, &params, Shard { index: i, count: 2 }, &quiet).unwrap();
    }
    build::finish(&input, &out3, &quiet).unwrap();
    assert_same(&snapshot(&out1), &snapshot(&out3), "shards");

    // A missing shard is an error naming the frame.
    let out4 = tmp.path().join("ds4");
    build::work(&input, &out4, &params, Shard { index: 0, count: 2 }, &quiet).unwrap();
    let e = build::finish(&input, &out4, &quiet)
        .unwrap_err()
        .to_string();
    assert!(e.contains("shard"), "{e}");
}

#[test]
fn bad_inputs_are_reported() {
    let tmp = tempfile::tempdir().unwrap();
    let folder = sim_flight(tmp.path(), 6);
    // A missing image: the frame is skipped with a warning naming it.
    let mut flight = Flight::read(&folder).unwrap();
    let gone = flight.frames[1].image.clone();
    std::fs::remove_file(folder.join(&gone)).unwrap();
    let input = BuildInput {
        flight: flight.clone(),
        root: folder.clone(),
    };
    let out = tmp.path().join("ds");
    let report = build::build(&input, &out, &small_params(), &quiet).unwrap();
    assert!(
        report
            .warnings
            .iter()
            .any(|w| w.frame == flight.frames[1].name && w.message.contains(&gone)),
        "{:?}",
        report.warnings
    );
    // No frames at all: an error, not an empty dataset.
    flight.frames.clear();
    let empty = BuildInput {
        flight: flight.clone(),
        root: folder.clone(),
    };
    let e = build::build(&empty, &tmp.path().join("e"), &small_params(), &quiet)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no frames"), "{e}");
    // A map in another CRS than the flight: an error.
    let mut other = Flight::read(&folder).unwrap();
    other.crs = Some(skyloc_core::crs::Crs::from_epsg(32632));
    let rasters_crs = skyloc_core::raster::read_info(folder.join(&other.map.ortho[0])).unwrap();
    if rasters_crs.crs.is_some() {
        let e = build::build(
            &BuildInput {
                flight: other,
                root: folder.clone(),
            },
            &tmp.path().join("c"),
            &small_params(),
            &quiet,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("CRS"), "{e}");
    }
}

#[test]
fn brighton_survey_end_to_end() {
    let Some(dir) = skyloc_core::testing::shared_data("brighton") else {
        return;
    };
    let (flight, _warnings) = skyloc_dataset::inputs::odm::OdmSurvey::open(
        &dir,
        &skyloc_dataset::inputs::odm::OdmParams::default(),
    )
    .unwrap();
    assert_eq!(flight.frames.len(), 18);
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().join("flight");
    flight.write(&root).unwrap();
    let input = BuildInput::open(&root).unwrap();
    let mut params = small_params();
    params.tiles.scheme = skyloc_dataset::tiles::TileScheme::Gta { zooms: vec![2, 3] };
    let out = tmp.path().join("ds");
    let report = build::build(&input, &out, &params, &quiet).unwrap();
    let c = &report.counts;
    eprintln!("brighton: {c:?}");
    assert!(c.frames_paired >= 15, "{c:?}");
    assert!(c.clouds >= 15, "{c:?}");
}

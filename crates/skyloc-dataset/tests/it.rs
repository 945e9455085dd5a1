//! End-to-end dataset builds: a simulated flight through the whole
//! pipeline (determinism, resume, shards, bad input) and the real Brighton
//! survey.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use skyloc_dataset::build::{self, BuildInput, BuildParams, Progress, Shard};
use skyloc_dataset::gta;
use skyloc_io::flight::Flight;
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
        let cloud = skyloc_io::pointcloud::read(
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

    // Three shards, in any order, and a merge give the same dataset; each
    // shard cuts a disjoint third of the tiles.
    let out3 = tmp.path().join("ds3");
    let mut tiles_cut = 0;
    for i in [2, 0, 1] {
        let r = build::work(&input, &out3, &params, Shard { index: i, count: 3 }, &quiet).unwrap();
        let n: usize = r.counts.tiles_per_zoom.values().sum();
        assert!(n > 0, "shard {i} cut no tile");
        tiles_cut += n;
    }
    let merged = build::finish(&input, &out3, &quiet).unwrap();
    assert_eq!(
        tiles_cut,
        merged.counts.tiles_per_zoom.values().sum::<usize>()
    );
    assert_same(&snapshot(&out1), &snapshot(&out3), "shards");

    // A missing shard is an error naming the frame.
    let out4 = tmp.path().join("ds4");
    build::work(&input, &out4, &params, Shard { index: 0, count: 2 }, &quiet).unwrap();
    let e = build::finish(&input, &out4, &quiet)
        .unwrap_err()
        .to_string();
    assert!(e.contains("shard 1/2"), "{e}");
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
    let rasters_crs = skyloc_io::raster::read_info(folder.join(&other.map.ortho[0])).unwrap();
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
    // A DSM in another CRS than the flight: an error naming the DSM.
    let mut other = Flight::read(&folder).unwrap();
    other.crs = Some(skyloc_core::crs::Crs::from_epsg(32615));
    assert!(!other.map.dsm.is_empty());
    let mut dsm = skyloc_io::raster::read_f32(folder.join(&other.map.dsm[0])).unwrap();
    dsm.crs = Some(skyloc_core::crs::Crs::from_epsg(32616));
    skyloc_io::raster::geotiff::write_f32(
        &folder.join("dsm-other-crs.tif"),
        &dsm,
        &skyloc_io::raster::geotiff::WriteOptions::default(),
    )
    .unwrap();
    other.map.dsm = vec!["dsm-other-crs.tif".into()];
    let e = build::build(
        &BuildInput {
            flight: other,
            root: folder.clone(),
        },
        &tmp.path().join("d"),
        &small_params(),
        &quiet,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("dsm-other-crs.tif") && e.contains("DSM's CRS"),
        "{e}"
    );
    assert!(!tmp.path().join("d").join("tiles.json").exists());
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

/// Area of a convex polygon clipped by another (Sutherland-Hodgman, both
/// counter-clockwise); an implementation independent of skyloc-core's.
fn clipped_area(subject: &[[f64; 2]], clip: &[[f64; 2]]) -> f64 {
    let side = |a: [f64; 2], b: [f64; 2], p: [f64; 2]| {
        (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
    };
    let mut out: Vec<[f64; 2]> = subject.to_vec();
    for i in 0..clip.len() {
        let (a, b) = (clip[i], clip[(i + 1) % clip.len()]);
        let input = std::mem::take(&mut out);
        for j in 0..input.len() {
            let (p, q) = (input[j], input[(j + 1) % input.len()]);
            let (sp, sq) = (side(a, b, p), side(a, b, q));
            if sp >= 0.0 {
                out.push(p);
            }
            if (sp >= 0.0) != (sq >= 0.0) {
                let t = sp / (sp - sq);
                out.push([p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])]);
            }
        }
        if out.is_empty() {
            return 0.0;
        }
    }
    shoelace(&out)
}

fn shoelace(p: &[[f64; 2]]) -> f64 {
    (0..p.len())
        .map(|i| {
            let (a, b) = (p[i], p[(i + 1) % p.len()]);
            a[0] * b[1] - a[1] * b[0]
        })
        .sum::<f64>()
        / 2.0
}

/// Counter-clockwise order of a quadrilateral's corners (by angle about the
/// mean).
fn ccw(mut p: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    let n = p.len() as f64;
    let c = p
        .iter()
        .fold([0.0, 0.0], |s, v| [s[0] + v[0] / n, s[1] + v[1] / n]);
    p.sort_by(|a, b| {
        let ta = (a[1] - c[1]).atan2(a[0] - c[0]);
        let tb = (b[1] - c[1]).atan2(b[0] - c[0]);
        ta.total_cmp(&tb)
    });
    p
}

#[test]
fn uav_visloc_area_builds_a_lat_lon_dataset() {
    use skyloc_core::crs::Crs;
    use skyloc_core::raster::Raster;
    use skyloc_dataset::inputs::visloc::{
        RANGE_CSV, VisLocFlight, VisLocParams, geotransform_from_corners,
    };
    use skyloc_io::raster::geotiff::{WriteOptions, write_u8};
    // A UAV-VisLoc-like area "03": a lon/lat satellite map (its
    // georeference only in the range CSV, as some published maps), a
    // flight CSV and drone images.
    let tmp = tempfile::tempdir().unwrap();
    let area = tmp.path().join("03");
    std::fs::create_dir_all(area.join("drone")).unwrap();
    let (w, h) = (1200usize, 900usize);
    let corners = [32.3150, 119.8800, 32.3000, 119.9000]; // LT lat, lon, RB lat, lon
    let mut rgb = vec![0u8; w * h * 3];
    let mut s = 12345u64;
    for v in &mut rgb {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        *v = (s >> 56) as u8;
    }
    write_u8(
        &area.join("satellite03.tif"),
        &Raster::new(w, h, 3, rgb).unwrap(),
        &WriteOptions::default(),
    )
    .unwrap();
    std::fs::write(
        tmp.path().join(RANGE_CSV),
        format!(
            "mapname,LT_lat_map,LT_lon_map,RB_lat_map,RB_lon_map,region\n\
             satellite03.tif,{},{},{},{},Taizhou\n",
            corners[0], corners[1], corners[2], corners[3]
        ),
    )
    .unwrap();
    let mut csv = String::from("num,filename,date,lat,lon,height,Omega,Kappa,Phi1,Phi2\n");
    let mut truth = BTreeMap::new();
    for i in 0..20 {
        let (col, row) = (i % 5, i / 5);
        let lat = 32.3120 - 0.0025 * f64::from(row);
        let lon = 119.8840 + 0.0030 * f64::from(col);
        let height = 450.0 + 8.0 * f64::from(i);
        let heading = -170.0 + 17.0 * f64::from(i);
        let name = format!("03_{:04}.JPG", i + 1);
        image::RgbImage::from_pixel(40, 30, image::Rgb([40, 50, 60]))
            .save_with_format(area.join("drone").join(&name), image::ImageFormat::Jpeg)
            .unwrap();
        csv.push_str(&format!(
            "{},{name},2022-04-25 11:43:{:02},{lat},{lon},{height},0,0,{heading},{heading}\n",
            i + 1,
            i
        ));
        truth.insert(format!("03_{:04}.jpg", i + 1), (lat, lon, height, heading));
    }
    std::fs::write(area.join("03.csv"), csv).unwrap();

    let v = VisLocFlight::read(&area, &VisLocParams::default()).unwrap();
    assert_eq!(v.flight.frames.len(), 20);
    let input = BuildInput {
        flight: v.flight.clone(),
        root: area.clone(),
    };
    let mut params = BuildParams::default();
    params.tiles.scheme = skyloc_dataset::tiles::TileScheme::VisLoc { area: "03".into() };
    params.cloud = None;
    params.depth = None;
    let out = tmp.path().join("ds");
    let report = build::build(&input, &out, &params, &quiet).unwrap();
    let c = &report.counts;
    assert!(c.frames_paired >= 15 && c.queries >= 3, "{c:?}");

    // The tiles stay in EPSG:4326 with the georeference of the range CSV.
    let index = skyloc_dataset::tiles::TileIndex::read_json(&out.join("tiles.json")).unwrap();
    assert_eq!(index.crs, Some(Crs::from_epsg(4326)));
    assert_eq!(index.geo, geotransform_from_corners(corners, w, h));
    assert!(out.join("satellite/03_3_000_000.png").is_file());

    // Pair files in the UAV-VisLoc form, [lat, lon].
    let mut seen = 0;
    let mut checked = 0;
    let mut worst = 0.0f64;
    for file in [
        "same-area-drone2sate-train.json",
        "same-area-drone2sate-test.json",
    ] {
        let text = std::fs::read_to_string(out.join(file)).unwrap();
        assert!(text.contains("drone_loc_lat_lon") && !text.contains("drone_loc_x_y"));
        let records = gta::read_visloc_pairs(&out.join(file)).unwrap();
        for r in &records {
            seen += 1;
            let (lat, lon, height, heading) = truth[&r.drone_img_name];
            // A nadir camera: the footprint's centre is under the camera.
            assert!(
                (r.drone_loc_lat_lon[0] - lat).abs() < 1e-7
                    && (r.drone_loc_lat_lon[1] - lon).abs() < 1e-7,
                "{} at {:?}, CSV {lat}, {lon}",
                r.drone_img_name,
                r.drone_loc_lat_lon
            );
            assert_eq!(r.extra["drone_metadata"]["height"], height);
            // Every IoU against the reference's footprint (spherical metre
            // offsets, spec-dataset section 2) and tile square, clipped by an
            // independent routine, in lon/lat (affine to map pixels).
            let fp = ccw(
                skyloc_dataset::footprint::visloc_footprint(lat, lon, height, heading).to_vec(),
            );
            for ((name, weight), ll) in r
                .pair_pos_semipos_sate_img_list
                .iter()
                .zip(&r.pair_pos_semipos_sate_weight_list)
                .zip(&r.pair_pos_semipos_sate_loc_lat_lon_list)
            {
                let t = index.tiles.iter().find(|t| &t.name == name).unwrap();
                assert_eq!(*ll, {
                    let [lo, la] = t.center_lon_lat.unwrap();
                    [la, lo]
                });
                let square = ccw(t.corners.to_vec());
                let inter = clipped_area(&fp, &square);
                let iou = inter / (shoelace(&fp) + shoelace(&square) - inter);
                worst = worst.max((iou - weight).abs());
                assert!(
                    (iou - weight).abs() < 0.003,
                    "{} with {name}: IoU {weight} vs reference {iou}",
                    r.drone_img_name
                );
                checked += 1;
            }
        }
    }
    assert_eq!(seen, c.frames_paired);
    assert!(checked >= seen, "{checked} pairs checked");
    eprintln!(
        "UAV-VisLoc build: {} frames paired, {} queries, {checked} pairs, max |IoU - reference| {worst:.5}",
        c.frames_paired, c.queries
    );

    // Automatic GTA zoom levels measure the lon/lat map in metres: a
    // 1880 m wide map and footprint sides of 331-442 m keep the levels
    // whose tiles are 165-885 m (z = 2: 470 m, z = 3: 235 m).
    let mut gta = params.clone();
    gta.tiles.scheme = skyloc_dataset::tiles::TileScheme::Gta { zooms: Vec::new() };
    let r = build::build(&input, &tmp.path().join("gta"), &gta, &quiet).unwrap();
    let zooms: Vec<u32> = r.counts.tiles_per_zoom.keys().copied().collect();
    assert_eq!(zooms, vec![2, 3]);
    assert!(r.counts.queries >= 3, "{:?}", r.counts);

    // A map whose CRS neither matches the flight's nor converts to lon/lat
    // is an error naming the flight file.
    let mut bad = v.flight.clone();
    if let Some(g) = bad.map.ortho_georef.as_mut() {
        g.crs = Crs::from_epsg(2056);
    }
    let e = build::build(
        &BuildInput {
            flight: bad,
            root: area.clone(),
        },
        &tmp.path().join("bad"),
        &params,
        &quiet,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("lon/lat") && e.contains("flight.json"), "{e}");
}

use super::*;
use skyloc_core::elevation::ElevationModel;
use skyloc_core::pointcloud::PointCloud;
use skyloc_core::testing::shared_data;
use skyloc_io::raster::geotiff::{WriteOptions, write_f32, write_u8};

fn geo_u8(w: usize, h: usize, geo: GeoTransform, crs: Option<Crs>) -> Raster<u8> {
    let data = (0..w * h * 3).map(|i| (i * 7 % 251) as u8 + 1).collect();
    let mut r = Raster::new(w, h, 3, data).unwrap();
    r.geo = Some(geo);
    r.crs = crs;
    r
}

fn geo_f32(w: usize, h: usize, geo: GeoTransform, crs: Option<Crs>, v: f32) -> Raster<f32> {
    let mut r = Raster::new(w, h, 1, vec![v; w * h]).unwrap();
    r.geo = Some(geo);
    r.crs = crs;
    r
}

/// Independent bilinear sample of bands 0-2 (inside, away from edges).
fn sample_u8(r: &Raster<u8>, col: f64, row: f64) -> [u8; 3] {
    let (u, v) = (col - 0.5, row - 0.5);
    let (c0, r0) = (u.floor() as usize, v.floor() as usize);
    let (fu, fv) = (u - c0 as f64, v - r0 as f64);
    let mut out = [0u8; 3];
    for (b, o) in out.iter_mut().enumerate() {
        let g = |c: usize, rr: usize| f64::from(r.get(c, rr, b).unwrap());
        let s = (g(c0, r0) * (1.0 - fu) + g(c0 + 1, r0) * fu) * (1.0 - fv)
            + (g(c0, r0 + 1) * (1.0 - fu) + g(c0 + 1, r0 + 1) * fu) * fv;
        *o = s.round() as u8;
    }
    out
}

#[test]
fn autzen_from_the_cloud() {
    let (Some(jpg), Some(las), Some(wkt)) = (
        shared_data("autzen/autzen.jpg"),
        shared_data("autzen/autzen_trim.las"),
        shared_data("autzen/autzen-srs.wkt"),
    ) else {
        return;
    };
    let wkt = skyloc_core::fsutil::read_text(&wkt).unwrap();
    let params = RealSceneParams {
        ortho: vec![jpg],
        elevation: RealElevation::Cloud {
            path: las.clone(),
            cell_m: 5.0,
        },
        crs: Some(Crs::from_wkt(wkt)),
        ..Default::default()
    };
    let s = RealScene::open(&params).unwrap();
    assert!((s.metres_per_unit() - 0.3048).abs() < 1e-12);
    let info = s.info().clone();
    assert!(info.crs.is_none());
    assert!((info.gsd - 0.3048).abs() < 1e-9);
    // The highest DSM cell is the highest point, in metres.
    let cloud = skyloc_io::pointcloud::read(&las).unwrap();
    let zmax = cloud
        .positions
        .iter()
        .map(|p| p[2])
        .fold(f64::MIN, f64::max);
    assert!(
        (info.height_range.1 - zmax * 0.3048).abs() < 1e-3,
        "{:?} {zmax}",
        info.height_range
    );
    let c = [
        0.5 * (info.min[0] + info.max[0]),
        0.5 * (info.min[1] + info.max[1]),
    ];
    let w = s
        .window([c[0] - 60.0, c[1] - 45.0], [c[0] + 60.0, c[1] + 45.0], 0.5)
        .unwrap();
    assert!(w.width >= 240 && w.height >= 180);
    assert!(w.elevation.iter().all(|z| z.is_finite()));
    assert!(w.rgb.iter().all(|p| *p != [0, 0, 0]));
    let mean = w.elevation.iter().map(|&z| f64::from(z)).sum::<f64>() / w.elevation.len() as f64;
    assert!(mean > 100.0 && mean < 200.0, "mean elevation {mean} m");
    // Colour at a pixel centre = the JPEG's bilinear sample.
    let ortho = skyloc_io::raster::read_u8(&params.ortho[0]).unwrap();
    let [x, y] = w.pixel_center(100, 70);
    let [col, row] = ortho.map_to_pixel(x / 0.3048, y / 0.3048).unwrap();
    assert_eq!(w.rgb[70 * w.width + 100], sample_u8(&ortho, col, row));
    assert!(w.labels.is_none() && !info.has_labels);
}

#[test]
fn autzen_whole_ortho_with_ground_outside_the_lidar() {
    let (Some(jpg), Some(las), Some(wkt)) = (
        shared_data("autzen/autzen.jpg"),
        shared_data("autzen/autzen_trim.las"),
        shared_data("autzen/autzen-srs.wkt"),
    ) else {
        return;
    };
    let wkt = skyloc_core::fsutil::read_text(&wkt).unwrap();
    let params = |outside| RealSceneParams {
        ortho: vec![jpg.clone()],
        elevation: RealElevation::Cloud {
            path: las.clone(),
            cell_m: 5.0,
        },
        crs: Some(Crs::from_wkt(wkt.clone())),
        outside,
        ..Default::default()
    };
    let lidar = RealScene::open(&params(None)).unwrap();
    let whole = RealScene::open(&params(Some(OutsideElevation::Ground))).unwrap();
    let ortho = skyloc_io::raster::read_u8(&jpg).unwrap();
    let (w, h) = (ortho.width as f64 * 0.3048, ortho.height as f64 * 0.3048);
    let [a, b] = [whole.info().min, whole.info().max];
    assert!(((b[0] - a[0]) - w).abs() < 1e-6 && ((b[1] - a[1]) - h).abs() < 1e-6);
    // The LiDAR strip is a small part of the ortho.
    let [la, lb] = [lidar.info().min, lidar.info().max];
    assert!((lb[0] - la[0]) * (lb[1] - la[1]) < 0.1 * w * h);
    // Inside the strip both scenes agree; far from it the ground level is
    // between the lowest and highest LiDAR elevation.
    let c = [0.5 * (la[0] + lb[0]), 0.5 * (la[1] + lb[1])];
    assert_eq!(lidar.height_at(c[0], c[1]), whole.height_at(c[0], c[1]));
    let g = whole.height_at(a[0] + 10.0, b[1] - 10.0).unwrap();
    let (lo, hi) = lidar.info().height_range;
    assert!(g >= lo && g < hi, "ground {g} vs {lo}..{hi}");
    assert_eq!(whole.info().height_range, (lo, hi));
}

#[test]
fn brighton_from_the_dsm() {
    let (Some(ortho), Some(dsm)) = (
        shared_data("brighton/odm/odm_orthophoto.tif"),
        shared_data("brighton/odm/dsm.tif"),
    ) else {
        return;
    };
    let params = RealSceneParams {
        ortho: vec![ortho.clone()],
        elevation: RealElevation::Dsm(vec![dsm.clone()]),
        ..Default::default()
    };
    let s = RealScene::open(&params).unwrap();
    let info = s.info().clone();
    assert_eq!(s.metres_per_unit(), 1.0);
    assert_eq!(info.crs.as_ref().and_then(|c| c.epsg), Some(32615));
    assert!(info.gsd > 0.3 && info.gsd < 0.8, "gsd {}", info.gsd);
    let c = [
        0.5 * (info.min[0] + info.max[0]),
        0.5 * (info.min[1] + info.max[1]),
    ];
    let w = s
        .window([c[0] - 20.0, c[1] - 15.0], [c[0] + 20.0, c[1] + 15.0], 0.5)
        .unwrap();
    let mut raster = skyloc_io::raster::read_f32(&dsm).unwrap();
    if raster.bands > 1 {
        raster = Raster {
            data: raster.band(0).unwrap(),
            bands: 1,
            ..raster
        };
    }
    let mut checked = 0;
    for r in (0..w.height).step_by(3) {
        for col in (0..w.width).step_by(3) {
            let [x, y] = w.pixel_center(col, r);
            let z = w.elevation[r * w.width + col];
            if let Some(expected) = raster.height_at(x, y) {
                assert!((f64::from(z) - expected).abs() < 1e-3, "{z} vs {expected}");
                assert_eq!(s.height_at(x, y).map(|v| v as f32), Some(z));
                checked += 1;
            }
        }
    }
    assert!(checked > 100, "{checked}");
    let (lo, hi) = info.height_range;
    assert!(
        w.elevation
            .iter()
            .filter(|z| z.is_finite())
            .all(|&z| f64::from(z) >= lo - 1e-3 && f64::from(z) <= hi + 1e-3)
    );
}

#[test]
fn mosaic_equals_the_whole_image() {
    let Some(whole) = shared_data("rasterio/RGB.byte.tif") else {
        return;
    };
    let tiles: Vec<PathBuf> = (1..=4)
        .filter_map(|i| shared_data(&format!("rasterio/rgb{i}.tif")))
        .collect();
    assert_eq!(tiles.len(), 4);
    let one = RealScene::open(&RealSceneParams {
        ortho: vec![whole],
        ..Default::default()
    })
    .unwrap();
    let four = RealScene::open(&RealSceneParams {
        ortho: tiles,
        ..Default::default()
    })
    .unwrap();
    assert_eq!(one.info().min, four.info().min);
    assert_eq!(one.info().max, four.info().max);
    // A window across the centre (all four tiles), at an odd GSD.
    let (a, b) = (one.info().min, one.info().max);
    let c = [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])];
    let (lo, hi) = (
        [c[0] - 9000.0, c[1] - 7000.0],
        [c[0] + 9000.0, c[1] + 7000.0],
    );
    let wa = one.window(lo, hi, 130.0).unwrap();
    let wb = four.window(lo, hi, 130.0).unwrap();
    assert_eq!(wa.rgb, wb.rgb);
    assert!(wa.rgb.iter().filter(|p| **p != [0, 0, 0]).count() > wa.rgb.len() / 2);
    // And the whole extent.
    let wa = one.window(a, b, 450.0).unwrap();
    let wb = four.window(a, b, 450.0).unwrap();
    assert_eq!(wa.rgb, wb.rgb);
}

#[test]
fn crs_mismatch_no_overlap_no_georeference_no_elevation() {
    let dir = tempfile::tempdir().unwrap();
    let opts = WriteOptions::default();
    let utm15 = || Some(Crs::from_epsg(32615));
    let geo = GeoTransform::north_up(500_000.0, 4_000_100.0, 1.0, 1.0);
    let ortho = dir.path().join("ortho.tif");
    write_u8(&ortho, &geo_u8(100, 100, geo, utm15()), &opts).unwrap();
    let dsm_other = dir.path().join("dsm16.tif");
    let utm16 = Some(Crs::from_epsg(32616));
    write_f32(&dsm_other, &geo_f32(50, 50, geo, utm16, 10.0), &opts).unwrap();
    let far = GeoTransform::north_up(600_000.0, 4_000_100.0, 1.0, 1.0);
    let dsm_far = dir.path().join("far.tif");
    write_f32(&dsm_far, &geo_f32(50, 50, far, utm15(), 10.0), &opts).unwrap();
    let dsm_nan = dir.path().join("nan.tif");
    write_f32(&dsm_nan, &geo_f32(50, 50, geo, utm15(), f32::NAN), &opts).unwrap();
    let dsm_ok = dir.path().join("ok.tif");
    write_f32(&dsm_ok, &geo_f32(50, 60, geo, None, 12.5), &opts).unwrap();
    let bare = dir.path().join("bare.tif");
    let mut no_geo = geo_u8(10, 10, geo, None);
    no_geo.geo = None;
    write_u8(&bare, &no_geo, &opts).unwrap();

    let open = |o: &Path, d: &Path| {
        RealScene::open(&RealSceneParams {
            ortho: vec![o.to_path_buf()],
            elevation: RealElevation::Dsm(vec![d.to_path_buf()]),
            ..Default::default()
        })
    };
    let msg = |r: Result<RealScene>| match r {
        Err(Error::Scene(m)) => m,
        other => panic!("expected a scene error, got {other:?}"),
    };
    let m = msg(open(&ortho, &dsm_other));
    assert!(m.contains("CRS mismatch") && m.contains("dsm16.tif"), "{m}");
    let m = msg(open(&ortho, &dsm_far));
    assert!(m.contains("do not overlap") && m.contains("far.tif"), "{m}");
    let m = msg(open(&ortho, &dsm_nan));
    assert!(
        m.contains("no valid elevation") && m.contains("nan.tif"),
        "{m}"
    );
    let m = msg(open(&bare, &dsm_ok));
    assert!(
        m.contains("no georeference") && m.contains("bare.tif"),
        "{m}"
    );
    // The DSM without CRS takes the ortho's; the extent is the intersection.
    let s = open(&ortho, &dsm_ok).unwrap();
    assert_eq!(s.info().min, [500_000.0, 4_000_040.0]);
    assert_eq!(s.info().max, [500_050.0, 4_000_100.0]);
    assert_eq!(s.info().crs.as_ref().and_then(|c| c.epsg), Some(32615));
    assert_eq!(s.info().height_range, (12.5, 12.5));
    assert_eq!(s.height_at(500_010.0, 4_000_050.0), Some(12.5));
    assert_eq!(s.height_at(500_060.0, 4_000_050.0), None);
    // A missing file is a core error naming it.
    let e = open(&ortho, &dir.path().join("missing.tif")).unwrap_err();
    assert!(e.to_string().contains("missing.tif"), "{e}");
}

#[test]
fn outside_elevation_extends_the_scene_to_the_whole_ortho() {
    // A 100 x 100 m ortho; a 50 x 60 m DSM in its north-west corner whose
    // lowest 10 % of cells are 2 m, the rest 12.5 m, and one NaN hole.
    let dir = tempfile::tempdir().unwrap();
    let opts = WriteOptions::default();
    let geo = GeoTransform::north_up(500_000.0, 4_000_100.0, 1.0, 1.0);
    let ortho = dir.path().join("ortho.tif");
    write_u8(
        &ortho,
        &geo_u8(100, 100, geo, Some(Crs::from_epsg(32615))),
        &opts,
    )
    .unwrap();
    let mut dsm = geo_f32(50, 60, geo, None, 12.5);
    for z in dsm.data.iter_mut().take(300) {
        *z = 2.0;
    }
    dsm.data[2000] = f32::NAN;
    let dsm_path = dir.path().join("dsm.tif");
    write_f32(&dsm_path, &dsm, &opts).unwrap();
    let open = |outside| {
        RealScene::open(&RealSceneParams {
            ortho: vec![ortho.clone()],
            elevation: RealElevation::Dsm(vec![dsm_path.clone()]),
            outside,
            ..Default::default()
        })
    };
    let inside = (500_030.5, 4_000_070.5); // row 29, col 30: 12.5 m
    let beyond = (500_080.0, 4_000_020.0); // outside the DSM
    // Nearest-rank 5th percentile of 2999 valid samples: rank 150 of the
    // sorted values, one of the 300 cells at 2 m.
    let s = open(Some(OutsideElevation::Ground)).unwrap();
    assert_eq!(s.info().min, [500_000.0, 4_000_000.0]);
    assert_eq!(s.info().max, [500_100.0, 4_000_100.0]);
    assert_eq!(s.info().height_range, (2.0, 12.5));
    assert_eq!(s.height_at(inside.0, inside.1), Some(12.5));
    assert_eq!(s.height_at(beyond.0, beyond.1), Some(2.0));
    // The NaN hole (row 40, col 0) takes the fallback at its own centre.
    assert_eq!(s.height_at(500_000.5, 4_000_059.5), Some(2.0));
    let c = open(Some(OutsideElevation::Constant(-7.0))).unwrap();
    assert_eq!(c.info().height_range, (-7.0, 12.5));
    assert_eq!(c.height_at(beyond.0, beyond.1), Some(-7.0));
    assert_eq!(c.height_at(inside.0, inside.1), Some(12.5));
    // Without it the scene is the overlap, as before.
    let n = open(None).unwrap();
    assert_eq!(n.info().max, [500_050.0, 4_000_100.0]);
    assert_eq!(n.height_at(beyond.0, beyond.1), None);
    let bad = open(Some(OutsideElevation::Constant(f64::NAN))).unwrap_err();
    assert!(bad.to_string().contains("outside elevation"), "{bad}");
}

#[test]
fn alpha_zero_is_no_data() {
    let dir = tempfile::tempdir().unwrap();
    let geo = GeoTransform::north_up(0.0, 10.0, 1.0, 1.0);
    let mut data = Vec::new();
    for i in 0..100 {
        let alpha = if i % 10 < 5 { 255 } else { 0 };
        data.extend_from_slice(&[200, 100, 50, alpha]);
    }
    let mut r = Raster::new(10, 10, 4, data).unwrap();
    r.geo = Some(geo);
    let path = dir.path().join("rgba.tif");
    write_u8(&path, &r, &WriteOptions::default()).unwrap();
    let s = RealScene::open(&RealSceneParams {
        ortho: vec![path],
        elevation: RealElevation::Flat(3.0),
        ..Default::default()
    })
    .unwrap();
    let w = s.window([0.0, 0.0], [10.0, 10.0], 1.0).unwrap();
    for (i, p) in w.rgb.iter().enumerate() {
        let expected = if i % 10 < 5 {
            [200, 100, 50]
        } else {
            [0, 0, 0]
        };
        assert_eq!(*p, expected, "pixel {i}");
    }
    assert!(w.elevation.iter().all(|&z| z == 3.0));
}

#[test]
fn cloud_gridding_takes_the_highest_point_and_fills_small_holes() {
    // Points on a 1 m lattice over [0, 20) x [0, 20), with a 3 x 3 cell hole
    // at (10..13, 10..13); two points in cell (2, 2).
    let mut pts = Vec::new();
    for j in 0..20 {
        for i in 0..20 {
            if (10..13).contains(&i) && (10..13).contains(&j) {
                continue;
            }
            pts.push([i as f64 + 0.5, j as f64 + 0.5, 1.0]);
        }
    }
    pts.push([2.7, 2.7, 5.0]);
    let cloud = PointCloud::from_positions(pts);
    let r = grid_cloud(Path::new("mem"), cloud.clone(), 1.0, 2).unwrap();
    let geo = r.geo.unwrap();
    let at = |r: &Raster<f32>, x: f64, y: f64| {
        let [c, rr] = r.geo.unwrap().map_to_pixel(x, y).unwrap();
        r.get(c as usize, rr as usize, 0).unwrap()
    };
    assert_eq!(geo.pixel_size(), [1.0, 1.0]);
    assert_eq!(at(&r, 2.5, 2.5), 5.0);
    assert_eq!(at(&r, 11.5, 11.5), 1.0); // filled in two passes
    assert_eq!(at(&r, 5.5, 5.5), 1.0);
    // One pass does not reach the hole's centre.
    let r1 = grid_cloud(Path::new("mem"), cloud, 1.0, 1).unwrap();
    assert!(at(&r1, 11.5, 11.5).is_nan());
    assert_eq!(at(&r1, 10.5, 11.5), 1.0);
}

#[test]
fn linear_units() {
    let feet = r#"PROJCS["x",GEOGCS["g",DATUM["d",SPHEROID["s",6378137,298.25]],PRIMEM["Greenwich",0],UNIT["degree",0.0174532925199433]],PROJECTION["Lambert_Conformal_Conic_2SP"],PARAMETER["false_easting",1312335.958005249],UNIT["foot",0.3048,AUTHORITY["EPSG","9002"]]]"#;
    assert_eq!(metres_per_unit_of(&Crs::from_wkt(feet)).unwrap(), 0.3048);
    let compound =
        format!(r#"COMPD_CS["c",{feet},VERT_CS["v",VERT_DATUM["n",2005],UNIT["foot",0.3048]]]"#);
    assert_eq!(
        metres_per_unit_of(&Crs::from_wkt(compound)).unwrap(),
        0.3048
    );
    let wkt2 = r#"PROJCRS["p",BASEGEOGCRS["g",DATUM["d",ELLIPSOID["e",6378137,298.257,LENGTHUNIT["metre",1]]]],CONVERSION["c",METHOD["m"],PARAMETER["k",0.9996,SCALEUNIT["unity",1]]],CS[Cartesian,2],AXIS["E",east,LENGTHUNIT["US survey foot",0.304800609601219]],AXIS["N",north]]"#;
    let k = metres_per_unit_of(&Crs::from_wkt(wkt2)).unwrap();
    assert!((k - 0.304800609601219).abs() < 1e-15);
    assert_eq!(metres_per_unit_of(&Crs::from_epsg(32615)).unwrap(), 1.0);
    assert!(metres_per_unit_of(&Crs::from_epsg(4326)).is_err());
    let geog = r#"GEOGCS["WGS 84",DATUM["d",SPHEROID["s",6378137,298.25]],UNIT["degree",0.0174]]"#;
    assert!(metres_per_unit_of(&Crs::from_wkt(geog)).is_err());
    if let Some(p) = shared_data("autzen/autzen-srs.wkt") {
        let wkt = skyloc_core::fsutil::read_text(&p).unwrap();
        assert_eq!(metres_per_unit_of(&Crs::from_wkt(wkt)).unwrap(), 0.3048);
    }
}

use super::*;
use skyloc_core::geodesy::lon_lat_to_utm;
use skyloc_core::raster::Raster;
use skyloc_io::raster::geotiff::{WriteOptions, write_u8};

/// Corners of the synthetic map: LT lat/lon, RB lat/lon.
const CORNERS: [f64; 4] = [32.36, 119.80, 32.29, 119.90];
const MAP_W: usize = 10;
const MAP_H: usize = 7;

fn write_map(path: &Path, georef: bool) {
    let mut r = Raster::new(MAP_W, MAP_H, 3, vec![90u8; MAP_W * MAP_H * 3]).unwrap();
    if georef {
        r.geo = Some(geotransform_from_corners(CORNERS, MAP_W, MAP_H));
        r.crs = Some(Crs::from_epsg(VISLOC_MAP_EPSG));
    }
    write_u8(path, &r, &WriteOptions::default()).unwrap();
}

fn write_jpeg(path: &Path, w: u32, h: u32) {
    image::RgbImage::from_pixel(w, h, image::Rgb([50, 60, 70]))
        .save(path)
        .unwrap();
}

/// A UAV-VisLoc-like tree: root/03/{03.csv, drone/, satellite03.tif} and
/// root/satellite_coordinates_range.csv.
fn make_area(root: &Path, csv: &str, georef: bool) -> PathBuf {
    let area = root.join("03");
    std::fs::create_dir_all(area.join("drone")).unwrap();
    for i in 1..=4 {
        write_jpeg(&area.join(format!("drone/03_000{i}.JPG")), 30, 20);
    }
    write_map(&area.join("satellite03.tif"), georef);
    std::fs::write(area.join("03.csv"), csv).unwrap();
    std::fs::write(
        root.join(RANGE_CSV),
        format!(
            "mapname,LT_lat_map,LT_lon_map,RB_lat_map,RB_lon_map,region\n\
             satellite03.tif,{},{},{},{},Taizhou\n\
             satellite04.tif,bad,1,2,3,x\n",
            CORNERS[0], CORNERS[1], CORNERS[2], CORNERS[3]
        ),
    )
    .unwrap();
    area
}

const GOOD_CSV: &str = "\u{feff}num,filename,date,lat,lon,height,Omega,Kappa,Phi1,Phi2\n\
1,03_0001.JPG,2022-04-25 11:43:10,32.33,119.85,500.0,0.5,-0.3,30.0,31.0\n\
2,03_0002.JPG,2022-04-25 11:43:13,32.331,119.851,510.0,0.1,0.2,-120.5,-119.0\n\
3,03_0003.JPG,2022-04-25 11:43:16,abc,119.852,505.0,0.1,0.2,10,11\n\
4,03_0004.JPG,2022-04-25 11:43:19,32.332\n\
\n\
5,03_0009.JPG,2022-04-25 11:43:22,32.333,119.853,505.0,0.1,0.2,10,11\n\
6,03_0003.JPG,2022-04-25 11:43:25,32.334,119.854,520.0,0.0,0.0,179.0,178.0\n";

fn bearing_of_image_top(pose: &Pose) -> f64 {
    let r = pose.rotation_matrix();
    (-r[1][0]).atan2(-r[1][1]).to_degrees()
}

#[test]
fn synthetic_area() {
    let tmp = tempfile::tempdir().unwrap();
    let area = make_area(tmp.path(), GOOD_CSV, true);
    let v = VisLocFlight::read(&area, &VisLocParams::default()).unwrap();
    let f = &v.flight;
    assert_eq!(f.frames.len(), 3, "{:?}", v.warnings);
    // Line 4: bad lat; line 5: too few fields; line 7: missing image; the
    // bad range-CSV row.
    let msgs: Vec<&str> = v.warnings.iter().map(|w| w.message.as_str()).collect();
    assert_eq!(v.warnings.len(), 4, "{msgs:?}");
    assert!(
        msgs.iter()
            .any(|m| m.contains("03.csv:4:") && m.contains("lat \"abc\"")),
        "{msgs:?}"
    );
    assert!(
        msgs.iter()
            .any(|m| m.contains("03.csv:5:") && m.contains("no lon")),
        "{msgs:?}"
    );
    assert!(
        msgs.iter()
            .any(|m| m.contains("03.csv:7:") && m.contains("03_0009.JPG")),
        "{msgs:?}"
    );
    assert!(
        msgs.iter()
            .any(|m| m.contains("satellite_coordinates_range.csv:3:")),
        "{msgs:?}"
    );

    // World frame: UTM 50N (lon 119.85).
    assert_eq!(f.crs.as_ref().and_then(|c| c.epsg), Some(32650));
    assert_eq!(v.map.source, GeorefSource::GeoTiff);
    assert_eq!(v.map.zone.to_epsg(), 32650);
    assert!(Path::new(&f.map.ortho[0]).is_absolute());
    assert_eq!(f.generator["map_crs"], "EPSG:4326");

    let names: Vec<&str> = f.frames.iter().map(|x| x.name.as_str()).collect();
    assert_eq!(names, ["03_0001", "03_0002", "03_0003"]);
    let expected = [
        (32.33, 119.85, 500.0, 30.0),
        (32.331, 119.851, 510.0, -120.5),
        (32.334, 119.854, 520.0, 179.0),
    ];
    for (fr, (lat, lon, h, heading)) in f.frames.iter().zip(expected) {
        assert!(Path::new(&fr.image).is_file());
        assert_eq!(fr.sequence.as_deref(), Some("03"));
        assert_eq!(fr.height_above_ground, Some(h));
        let pose = fr.pose().unwrap();
        let c = pose.camera_center();
        let utm = lon_lat_to_utm(lon, lat).unwrap();
        assert!(
            (c[0] - utm.easting).abs() < 1e-6
                && (c[1] - utm.northing).abs() < 1e-6
                && (c[2] - h).abs() < 1e-9
        );
        assert!((pose.viewing_direction()[2] + 1.0).abs() < 1e-12, "nadir");
        // Image top along the heading (true north), i.e. heading - convergence in grid axes.
        let b = bearing_of_image_top(&pose);
        let d = (b - (heading - utm.convergence_deg) + 540.0) % 360.0 - 180.0;
        assert!(d.abs() < 1e-9, "{b} vs {heading}");

        // Footprint on z = 0 vs the reference's heading rectangle: half
        // extents h tan(33.48/2) along the heading, h tan(48.44/2) across.
        let k = f.intrinsics(fr).unwrap();
        let fp = skyloc_core::camera::footprint_on_plane(&pose, &k, 0.0).unwrap();
        let a = (heading - utm.convergence_deg).to_radians();
        let (along, across) = ([a.sin(), a.cos()], [a.cos(), -a.sin()]);
        let (mut max_along, mut max_across) = (0.0f64, 0.0f64);
        for p in &fp.vertices {
            let (dx, dy) = (p[0] - c[0], p[1] - c[1]);
            max_along = max_along.max((dx * along[0] + dy * along[1]).abs());
            max_across = max_across.max((dx * across[0] + dy * across[1]).abs());
        }
        assert!(
            (max_along - h * (VISLOC_VFOV_DEG / 2.0).to_radians().tan()).abs() < 1e-6,
            "{max_along}"
        );
        assert!(
            (max_across - h * (VISLOC_HFOV_DEG / 2.0).to_radians().tan()).abs() < 1e-6,
            "{max_across}"
        );
    }
    assert_eq!(f.frames[0].timestamp, 0.0);
    assert_eq!(f.frames[1].timestamp, 3.0);
    assert_eq!(f.frames[2].timestamp, 15.0);
    let cam = &f.cameras["visloc-30x20"];
    assert!((cam.fx - 15.0 / (VISLOC_HFOV_DEG / 2.0).to_radians().tan()).abs() < 1e-9);
    assert!((cam.fy - 10.0 / (VISLOC_VFOV_DEG / 2.0).to_radians().tan()).abs() < 1e-9);

    // Map pixel of a world point and back.
    let fr = &f.frames[0];
    let c = fr.pose().unwrap().camera_center();
    let px = v.map.world_to_pixel(c[0], c[1]).unwrap();
    let expect_col = (119.85 - CORNERS[1]) / (CORNERS[3] - CORNERS[1]) * MAP_W as f64;
    let expect_row = (CORNERS[0] - 32.33) / (CORNERS[0] - CORNERS[2]) * MAP_H as f64;
    assert!(
        (px[0] - expect_col).abs() < 1e-6 && (px[1] - expect_row).abs() < 1e-6,
        "{px:?}"
    );
    let back = v.map.pixel_to_world(px[0], px[1]);
    assert!((back[0] - c[0]).abs() < 1e-6 && (back[1] - c[1]).abs() < 1e-6);

    // The flight writes and reads back.
    let out = tmp.path().join("out");
    f.write(&out).unwrap();
    assert_eq!(&Flight::read(&out).unwrap(), f);
}

#[test]
fn georef_from_range_csv_and_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let area = make_area(tmp.path(), GOOD_CSV, false);
    let v = VisLocFlight::read(&area, &VisLocParams::default()).unwrap();
    assert_eq!(v.map.source, GeorefSource::RangeCsv);
    let g = geotransform_from_corners(CORNERS, MAP_W, MAP_H);
    assert_eq!(v.map.geo, g);
    assert_eq!(g.pixel_to_map(0.0, 0.0), [CORNERS[1], CORNERS[0]]);
    let rb = g.pixel_to_map(MAP_W as f64, MAP_H as f64);
    assert!((rb[0] - CORNERS[3]).abs() < 1e-12 && (rb[1] - CORNERS[2]).abs() < 1e-12);

    // Phi2 as heading.
    let p = VisLocParams {
        heading: VisLocHeading::Phi2,
        ..VisLocParams::default()
    };
    let v2 = VisLocFlight::read(&area, &p).unwrap();
    let pose = v2.flight.frames[0].pose().unwrap();
    let gamma = lon_lat_to_utm(119.85, 32.33).unwrap().convergence_deg;
    assert!((bearing_of_image_top(&pose) - (31.0 - gamma)).abs() < 1e-9);

    // No range CSV and no georeference: error naming the map.
    std::fs::remove_file(tmp.path().join(RANGE_CSV)).unwrap();
    let e = VisLocFlight::read(&area, &VisLocParams::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("satellite03.tif") && e.contains("georeference"),
        "{e}"
    );

    // Missing heading column: error naming the file and the column.
    let tmp2 = tempfile::tempdir().unwrap();
    let area2 = make_area(
        tmp2.path(),
        "num,filename,date,lat,lon,height,Omega,Kappa,Phi2\n1,03_0001.JPG,x,32.33,119.85,500,0,0,1\n",
        true,
    );
    let e = VisLocFlight::read(&area2, &VisLocParams::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("03.csv") && e.contains("\"Phi1\""), "{e}");
    // Missing range column.
    std::fs::write(
        tmp2.path().join(RANGE_CSV),
        "mapname,LT_lat_map,LT_lon_map,RB_lat_map\n",
    )
    .unwrap();
    let e = read_range_csv(&tmp2.path().join(RANGE_CSV))
        .unwrap_err()
        .to_string();
    assert!(e.contains(RANGE_CSV) && e.contains("RB_lon_map"), "{e}");

    std::fs::remove_file(tmp2.path().join(RANGE_CSV)).unwrap();
    // Only bad rows: error naming the CSV.
    std::fs::write(
        area2.join("03.csv"),
        "filename,lat,lon,height,Phi1\n03_0001.JPG,nan,1,2,3\n",
    )
    .unwrap();
    let e = VisLocFlight::read(&area2, &VisLocParams::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("03.csv") && e.contains("no usable frame"), "{e}");

    // Missing folder and bad parameters.
    let e = VisLocFlight::read(&tmp2.path().join("99"), &VisLocParams::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("99"), "{e}");
    let bad = VisLocParams {
        hfov_deg: 0.0,
        ..VisLocParams::default()
    };
    assert!(VisLocFlight::read(&area2, &bad).is_err());
}

#[test]
fn dates() {
    assert_eq!(parse_date("1970-01-01 00:00:00"), Some(0.0));
    assert_eq!(parse_date("1970/1/2 01:00"), Some(86_400.0 + 3600.0));
    assert_eq!(
        parse_date("2022:04:25 11:43:10.5").map(|t| t.fract()),
        Some(0.5)
    );
    assert_eq!(parse_date("yesterday"), None);
}

use super::*;
use skyloc_core::geodesy::lon_lat_to_utm;
use skyloc_core::raster::Raster;
use skyloc_core::testing::shared_data;
use skyloc_io::raster::geotiff::{WriteOptions, write_u8};

/// Independent reading of shots.geojson: filename -> (lon, lat, alt, rotation).
fn raw_shots(path: &Path) -> BTreeMap<String, ([f64; 3], [f64; 3])> {
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let mut out = BTreeMap::new();
    for f in v["features"].as_array().unwrap() {
        let c: Vec<f64> = f["geometry"]["coordinates"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let r: Vec<f64> = f["properties"]["rotation"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        out.insert(
            f["properties"]["filename"].as_str().unwrap().to_string(),
            ([c[0], c[1], c[2]], [r[0], r[1], r[2]]),
        );
    }
    out
}

fn heading_deg(pose: &Pose) -> f64 {
    // Image "up" (camera −y) in world axes, bearing clockwise from grid north.
    let r = pose.rotation_matrix(); // world -> camera; rows are camera axes in world.
    let up = [-r[1][0], -r[1][1]];
    up[0].atan2(up[1]).to_degrees()
}

fn wrap180(a: f64) -> f64 {
    let mut r = a % 360.0;
    if r > 180.0 {
        r -= 360.0;
    }
    if r <= -180.0 {
        r += 360.0;
    }
    r
}

#[test]
fn brighton_reconstruction() {
    let Some(dir) = shared_data("brighton") else {
        return;
    };
    let (flight, warnings) = OdmSurvey::open(&dir, &OdmParams::default()).unwrap();
    assert!(warnings.is_empty(), "{warnings:?}");
    assert_eq!(flight.frames.len(), 18);
    assert_eq!(flight.crs.as_ref().and_then(|c| c.epsg), Some(32615));
    assert_eq!(flight.generator["pose_source"], "reconstruction");
    assert_eq!(flight.generator["shots_rotation_frame"], "topocentric");
    assert!(Path::new(&flight.map.ortho[0]).is_absolute());
    assert!(flight.map.ortho[0].ends_with("odm_orthophoto.tif"));
    assert!(flight.map.dsm[0].ends_with("dsm.tif"));
    assert!(flight.map.cloud.as_deref().unwrap().ends_with("model.laz"));
    flight.validate(&dir).unwrap();

    // Camera: normalised focal 0.5617 of max(1000, 562).
    assert_eq!(flight.cameras.len(), 1);
    let cam = flight.cameras.values().next().unwrap();
    assert_eq!((cam.width, cam.height), (1000, 562));
    assert!(
        (cam.fx - 0.561_690_596_908_782_4 * 1000.0).abs() < 1e-9,
        "{}",
        cam.fx
    );
    assert_eq!(cam.fx, cam.fy);
    assert_eq!((cam.cx, cam.cy), (500.0, 281.0));
    assert_eq!((cam.k1, cam.k2), (0.006, 0.016));

    let raw = raw_shots(&dir.join("odm/shots.geojson"));
    let mut sum_h = 0.0;
    let mut max_h: f64 = 0.0;
    let mut yaw_diffs = Vec::new();
    let mut prev_t = -1.0;
    for f in &flight.frames {
        assert!(Path::new(&f.image).is_file(), "{}", f.image);
        assert!(f.timestamp >= prev_t);
        prev_t = f.timestamp;
        let pose = f.pose().unwrap();
        let c = pose.camera_center();
        let (lla, rot) = raw[&format!("{}.JPG", f.name)];
        let utm = lon_lat_to_utm(lla[0], lla[1]).unwrap();
        assert_eq!(utm.zone.to_epsg(), 32615);
        let d = ((c[0] - utm.easting).powi(2)
            + (c[1] - utm.northing).powi(2)
            + (c[2] - lla[2]).powi(2))
        .sqrt();
        assert!(d < 0.01, "{}: centre {d} m from the Point", f.name);
        // Nadir: optical axis nearly straight down.
        let v = pose.viewing_direction();
        assert!(v[2] < -0.99, "{}: viewing direction {v:?}", f.name);
        // The rotation is the file's axis-angle up to the convergence about z.
        let q_file = Quat::from_axis_angle(rot).unwrap();
        let ang = q_file.angle_to(&pose.rotation).to_degrees();
        let gamma = flight.generator["grid_convergence_deg"].as_f64().unwrap();
        assert!((ang - gamma.abs()).abs() < 1e-6, "{ang} vs {gamma}");
        // About 40 m above the ground.
        let hag = f.height_above_ground.unwrap();
        assert!((30.0..50.0).contains(&hag), "{}: {hag}", f.name);

        let prior = f.prior.unwrap().pose().unwrap();
        let p = prior.camera_center();
        let dh = ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2)).sqrt();
        sum_h += dh;
        max_h = max_h.max(dh);
        yaw_diffs.push(wrap180(heading_deg(&pose) - heading_deg(&prior)));
        assert!(prior.viewing_direction()[2] < -0.99);
    }
    let n = flight.frames.len() as f64;
    // The XMP gimbal yaw agrees with the reconstruction within a few degrees
    // on the outbound legs and is 180 degrees off on the return leg
    // (DJI_0024-0029: the pixels side with the reconstruction, see
    // brighton_poses_match_the_ortho).
    let same: Vec<f64> = yaw_diffs
        .iter()
        .copied()
        .filter(|d| d.abs() < 10.0)
        .collect();
    let flipped = yaw_diffs
        .iter()
        .filter(|d| (d.abs() - 180.0).abs() < 15.0)
        .count();
    let mean_yaw = same.iter().sum::<f64>() / same.len() as f64;
    let max_yaw = same.iter().fold(0.0f64, |m, d| m.max(d.abs()));
    eprintln!(
        "brighton EXIF vs reconstruction: horizontal centre difference mean {:.2} m, max {:.2} m; \
         heading recon - gimbal: {} frames within 10 deg (mean {mean_yaw:.2}, max |d| {max_yaw:.2}), \
         {flipped} frames 180 deg off",
        sum_h / n,
        max_h,
        same.len()
    );
    assert!(max_h < 10.0 && sum_h / n < 5.0, "{} {max_h}", sum_h / n);
    assert_eq!(same.len() + flipped, flight.frames.len(), "{yaw_diffs:?}");
    assert_eq!(flipped, 6, "{yaw_diffs:?}");

    // The flight folder written anywhere keeps the absolute paths.
    let out = tempfile::tempdir().unwrap();
    flight.write(out.path()).unwrap();
    let back = Flight::read(out.path()).unwrap();
    assert_eq!(back, flight);
    let img = Flight::resolve(out.path(), &back.frames[0].image);
    assert!(img.is_file());
}

#[test]
fn brighton_exif_only() {
    let Some(dir) = shared_data("brighton") else {
        return;
    };
    let params = OdmParams {
        use_reconstruction: false,
        height_from_dsm: false,
        ..OdmParams::default()
    };
    let (flight, warnings) = OdmSurvey::open(&dir, &params).unwrap();
    assert!(warnings.is_empty(), "{warnings:?}");
    assert_eq!(flight.frames.len(), 18);
    assert_eq!(flight.generator["pose_source"], "exif");
    for f in &flight.frames {
        assert!(f.prior.is_none());
        let m = read_photo_meta(Path::new(&f.image)).unwrap();
        let pose = f.pose().unwrap();
        let c = pose.camera_center();
        let utm = lon_lat_to_utm(m.lon_deg, m.lat_deg).unwrap();
        assert!((c[0] - utm.easting).abs() < 1e-6 && (c[1] - utm.northing).abs() < 1e-6);
        assert!((c[2] - m.dji.absolute_altitude_m.unwrap()).abs() < 1e-9);
        assert_eq!(f.height_above_ground, m.dji.relative_altitude_m);
        // Gimbal yaw (true north) + convergence = grid heading.
        let yaw = m.dji.gimbal_yaw_deg.unwrap();
        let h = heading_deg(&pose);
        assert!(
            wrap180(h - (yaw - utm.convergence_deg)).abs() < 0.5,
            "{}: {h} vs {yaw}",
            f.name
        );
        assert!(pose.viewing_direction()[2] < -0.99);
    }
}

#[test]
fn exif_pose_convention() {
    // A nadir DJI shot heading east, at a point with known convergence.
    let meta = PhotoMeta {
        path: "p.jpg".into(),
        width: 100,
        height: 50,
        exif_width: None,
        exif_height: None,
        make: None,
        model: None,
        datetime_original: None,
        timestamp_s: None,
        lat_deg: 46.84,
        lon_deg: -91.99,
        gps_altitude_m: Some(10.0),
        focal_length_mm: None,
        focal_length_35mm: Some(20.0),
        dji: DjiXmp {
            gimbal_yaw_deg: Some(90.0),
            gimbal_pitch_deg: Some(-90.0),
            ..DjiXmp::default()
        },
    };
    let zone = UtmZone::new(15, true).unwrap();
    let pose = exif_pose(&meta, zone).unwrap();
    let gamma = lon_lat_to_utm_zone(-91.99, 46.84, zone).convergence_deg;
    assert!(gamma > 0.5 && gamma < 1.0, "{gamma}");
    // Image top points east in true north terms: grid bearing 90 - gamma.
    assert!((heading_deg(&pose) - (90.0 - gamma)).abs() < 1e-9);
    assert!((pose.viewing_direction()[2] + 1.0).abs() < 1e-12);
    assert!((pose.camera_center()[2] - 10.0).abs() < 1e-9);
    let mut no_angles = meta.clone();
    no_angles.dji.gimbal_pitch_deg = None;
    let e = exif_pose(&no_angles, zone).unwrap_err().to_string();
    assert!(e.contains("p.jpg") && e.contains("Gimbal"), "{e}");
}

/// A small GeoTIFF ortho in `crs`.
fn write_ortho(path: &Path, epsg: u32) {
    let mut r = Raster::new(4, 4, 3, vec![100u8; 48]).unwrap();
    r.geo = Some(skyloc_core::raster::GeoTransform::north_up(
        566_000.0,
        5_188_000.0,
        1.0,
        1.0,
    ));
    r.crs = Some(Crs::from_epsg(epsg));
    std::fs::create_dir_all(path.parent().unwrap()).unwrap();
    write_u8(path, &r, &WriteOptions::default()).unwrap();
}

fn write_plain_jpeg(path: &Path) {
    let img = image::RgbImage::from_pixel(16, 8, image::Rgb([10, 20, 30]));
    img.save(path).unwrap();
}

#[test]
fn bad_inputs() {
    let tmp = tempfile::tempdir().unwrap();
    let missing = tmp.path().join("nope");
    let e = OdmSurvey::open(&missing, &OdmParams::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("nope") && e.contains("does not exist"), "{e}");

    // No ortho.
    let dir = tmp.path().join("survey");
    std::fs::create_dir_all(dir.join("images")).unwrap();
    let e = OdmSurvey::open(&dir, &OdmParams::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("survey") && e.contains("orthophoto"), "{e}");

    // Ortho, no photos.
    write_ortho(&dir.join("odm/odm_orthophoto.tif"), 32615);
    let e = OdmSurvey::open(&dir, &OdmParams::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("images") && e.contains("no JPEG"), "{e}");

    // Only a JPEG without EXIF: no usable frame, the error names the folder
    // and the first warning names the photo.
    write_plain_jpeg(&dir.join("images/plain.jpg"));
    std::fs::write(dir.join("images/broken.jpg"), b"not a jpeg").unwrap();
    let e = OdmSurvey::open(&dir, &OdmParams::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("no usable frame") && e.contains("survey"), "{e}");
    let e2 = read_photo_meta(&dir.join("images/plain.jpg"))
        .unwrap_err()
        .to_string();
    assert!(e2.contains("plain.jpg") && e2.contains("EXIF"), "{e2}");
    let e3 = read_photo_meta(&dir.join("images/broken.jpg"))
        .unwrap_err()
        .to_string();
    assert!(
        e3.contains("broken.jpg") && e3.contains("not a JPEG"),
        "{e3}"
    );

    // With one real photo (when the shared data is here): one frame, two
    // warnings naming the bad photos.
    if let Some(real) = shared_data("brighton/images/DJI_0018.JPG") {
        std::fs::copy(&real, dir.join("images/DJI_0018.JPG")).unwrap();
        let (flight, warnings) = OdmSurvey::open(&dir, &OdmParams::default()).unwrap();
        assert_eq!(flight.frames.len(), 1);
        assert_eq!(flight.frames[0].name, "DJI_0018");
        assert_eq!(warnings.len(), 2, "{warnings:?}");
        assert!(
            warnings
                .iter()
                .any(|w| w.frame == "plain.jpg" && w.message.contains("EXIF"))
        );
        assert!(warnings.iter().any(|w| w.frame == "broken.jpg"));
        let cam = flight.cameras.values().next().unwrap();
        // 35 mm focal 20 -> 20/36 of the width.
        assert!((cam.fx - 20.0 / 36.0 * 1000.0).abs() < 1e-9, "{}", cam.fx);

        // A shots.geojson that does not list it: warning, no frame, error.
        std::fs::write(
            dir.join("odm/shots.geojson"),
            r#"{"type":"FeatureCollection","features":[{"type":"Feature",
               "geometry":{"type":"Point","coordinates":[-91.99,46.84,200]},
               "properties":{"filename":"other.JPG","rotation":[3.1,0,0]}}]}"#,
        )
        .unwrap();
        let e = OdmSurvey::open(&dir, &OdmParams::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("no usable frame"), "{e}");
    }

    // Corrupt shots.geojson: an error naming it.
    std::fs::write(
        dir.join("odm/shots.geojson"),
        "{\"type\": \"FeatureCollection\", \"features\": [",
    )
    .unwrap();
    let e = OdmSurvey::open(&dir, &OdmParams::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("shots.geojson") && e.contains("not valid JSON"),
        "{e}"
    );
    std::fs::write(dir.join("odm/shots.geojson"), "{\"type\": \"Feature\"}").unwrap();
    let e = OdmSurvey::open(&dir, &OdmParams::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("shots.geojson") && e.contains("FeatureCollection"),
        "{e}"
    );
    std::fs::remove_file(dir.join("odm/shots.geojson")).unwrap();

    // Corrupt cameras.json.
    std::fs::write(
        dir.join("odm/cameras.json"),
        r#"{"c": {"projection_type": "fisheye", "width": 4, "height": 3, "focal": 1}}"#,
    )
    .unwrap();
    let e = OdmSurvey::open(&dir, &OdmParams::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("cameras.json") && e.contains("fisheye"), "{e}");
    std::fs::remove_file(dir.join("odm/cameras.json")).unwrap();

    // DSM in another CRS.
    write_ortho(&dir.join("odm/dsm.tif"), 32616);
    let e = OdmSurvey::open(&dir, &OdmParams::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("dsm.tif") && e.contains("32616"), "{e}");
    std::fs::remove_file(dir.join("odm/dsm.tif")).unwrap();

    // Ortho not in UTM.
    write_ortho(&dir.join("odm/odm_orthophoto.tif"), 3857);
    let e = OdmSurvey::open(&dir, &OdmParams::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("odm_orthophoto.tif") && e.contains("UTM"), "{e}");
}

#[test]
fn shots_and_cameras_parsing() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("shots.geojson");
    std::fs::write(
        &p,
        r#"{"type":"FeatureCollection","features":[
          {"type":"Feature","geometry":{"type":"Point","coordinates":[-91.99,46.84,200.5]},
           "properties":{"filename":"a.JPG","rotation":[3.14,0,0],"translation":[1,2,3],"camera":"c1","focal":0.5,"width":40,"height":30}},
          {"type":"Feature","geometry":{"type":"Point","coordinates":[-91.99,46.84]},
           "properties":{"filename":"b.JPG","rotation":[3.14,0,0]}},
          {"type":"Feature","geometry":null,"properties":{"rotation":[0,0,0]}}
        ]}"#,
    )
    .unwrap();
    let (shots, warnings) = read_shots(&p).unwrap();
    assert_eq!(shots.len(), 1);
    assert_eq!(shots[0].translation, Some([1.0, 2.0, 3.0]));
    assert_eq!(shots[0].camera.as_deref(), Some("c1"));
    assert_eq!((shots[0].width, shots[0].height), (Some(40), Some(30)));
    assert_eq!(warnings.len(), 2);
    assert_eq!(warnings[0].frame, "b.JPG");
    assert!(warnings[0].message.contains("shots.geojson") && warnings[0].message.contains("Point"));
    assert_eq!(warnings[1].frame, "feature 2");

    // A shot with a translation far from its Point is rejected.
    let zone = UtmZone::new(15, true).unwrap();
    let e = shot_pose(&shots[0], zone, false, 0.0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("a.JPG") && e.contains("Point"), "{e}");

    let c = tmp.path().join("cameras.json");
    std::fs::write(
        &c,
        r#"{"b1": {"projection_type": "brown", "width": 4000, "height": 3000,
                   "focal_x": 0.8, "focal_y": 0.81, "c_x": 0.01, "c_y": -0.02, "k1": -0.1, "k2": 0.02}}"#,
    )
    .unwrap();
    let cams = read_cameras(&c).unwrap();
    let fc = cams["b1"].flight_camera(1000, 750).unwrap();
    assert!((fc.fx - 800.0).abs() < 1e-9 && (fc.fy - 810.0).abs() < 1e-9);
    assert!((fc.cx - 510.0).abs() < 1e-9 && (fc.cy - 355.0).abs() < 1e-9);
    assert_eq!((fc.k1, fc.k2), (-0.1, 0.02));
    std::fs::write(&c, "[1, 2").unwrap();
    let e = read_cameras(&c).unwrap_err().to_string();
    assert!(e.contains("cameras.json") && e.contains("line"), "{e}");
}

/// Mean Pearson correlation between photo pixels and the ortho pixels they
/// project to (through `pose`, the camera with its distortion, onto the
/// DSM), over a coarse pixel grid.
fn ortho_correlation(
    img: &image::GrayImage,
    cam: &FlightCamera,
    pose: &Pose,
    ortho: &Raster<u8>,
    dsm: &Raster<f32>,
) -> f64 {
    const STEP: u32 = 25;
    let k = cam.intrinsics().unwrap();
    let dist = cam.distortion();
    let r = pose.rotation_matrix();
    let c = pose.camera_center();
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for v in (STEP / 2..img.height()).step_by(STEP as usize) {
        for u in (STEP / 2..img.width()).step_by(STEP as usize) {
            let pn = k.pixel_to_normalised([f64::from(u) + 0.5, f64::from(v) + 0.5]);
            let Ok(n) = dist.undistort_normalised(pn) else {
                continue;
            };
            let dc = [n[0], n[1], 1.0];
            let d: Vec<f64> = (0..3)
                .map(|i| (0..3).map(|j| r[j][i] * dc[j]).sum())
                .collect();
            let mut z = dsm.height_at(c[0], c[1]).unwrap_or(c[2] - 40.0);
            let mut x = [0.0; 2];
            for _ in 0..3 {
                let t = (z - c[2]) / d[2];
                x = [c[0] + t * d[0], c[1] + t * d[1]];
                z = dsm.height_at(x[0], x[1]).unwrap_or(z);
            }
            let Some([col, row]) = ortho.map_to_pixel(x[0], x[1]) else {
                continue;
            };
            if col < 0.0 || row < 0.0 {
                continue;
            }
            let (col, row) = (col as usize, row as usize);
            let (Some(rr), Some(gg), Some(bb)) = (
                ortho.get(col, row, 0),
                ortho.get(col, row, 1),
                ortho.get(col, row, 2),
            ) else {
                continue;
            };
            if ortho.bands > 3 && ortho.get(col, row, 3) == Some(0) {
                continue;
            }
            a.push(f64::from(img.get_pixel(u, v)[0]));
            b.push(0.299 * f64::from(rr) + 0.587 * f64::from(gg) + 0.114 * f64::from(bb));
        }
    }
    let n = a.len() as f64;
    if a.len() < 50 {
        return 0.0;
    }
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(&b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

/// The pose turned by `deg` about the vertical through its camera centre.
fn yawed(pose: &Pose, deg: f64) -> Pose {
    let q = enu_to_grid_rotation(&pose.rotation, deg).unwrap();
    Pose::from_rotation_and_center(q, pose.camera_center())
}

/// Independent check of the rotation frame with the pixels: photos
/// projected through the converted poses must match the ortho, best at
/// zero extra yaw (a UTM reading of the rotations would peak at +γ).
#[test]
fn brighton_poses_match_the_ortho() {
    let Some(dir) = shared_data("brighton") else {
        return;
    };
    let (flight, _) = OdmSurvey::open(&dir, &OdmParams::default()).unwrap();
    let ortho = skyloc_io::raster::read_u8(&flight.map.ortho[0]).unwrap();
    let dsm = read_f32(&flight.map.dsm[0]).unwrap();
    let gamma = flight.generator["grid_convergence_deg"].as_f64().unwrap();
    let offsets: Vec<f64> = (-8..=8).map(|i| f64::from(i) * 0.25).collect();
    let mut sums = vec![0.0; offsets.len()];
    let (mut recon, mut prior, mut flipped) = (0.0, 0.0, 0.0);
    let mut prior_by_frame = Vec::new();
    let n = flight.frames.len() as f64;
    for f in &flight.frames {
        let img = image::open(&f.image).unwrap().to_luma8();
        let cam = &flight.cameras[&f.camera];
        let pose = f.pose().unwrap();
        for (s, d) in sums.iter_mut().zip(&offsets) {
            *s += ortho_correlation(&img, cam, &yawed(&pose, *d), &ortho, &dsm) / n;
        }
        recon += ortho_correlation(&img, cam, &pose, &ortho, &dsm) / n;
        flipped += ortho_correlation(&img, cam, &yawed(&pose, 180.0), &ortho, &dsm) / n;
        let p = ortho_correlation(&img, cam, &f.prior.unwrap().pose().unwrap(), &ortho, &dsm);
        prior += p / n;
        prior_by_frame.push(format!("{}:{p:.2}", f.name));
    }
    let best = sums
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map(|(i, _)| offsets[i])
        .unwrap();
    eprintln!(
        "brighton photo/ortho correlation: reconstruction {recon:.3}, rotated 180 deg {flipped:.3}, \
         EXIF prior {prior:.3} ({}); extra-yaw scan {:?}, best {best} deg (gamma {gamma:.3})",
        prior_by_frame.join(" "),
        offsets
            .iter()
            .zip(&sums)
            .map(|(d, s)| format!("{d}:{s:.3}"))
            .collect::<Vec<_>>()
    );
    // Least-squares parabola through the scan: its vertex estimates the
    // residual yaw of the rotation frame.
    let (mut m, mut y) = ([[0.0f64; 3]; 3], [0.0f64; 3]);
    for (d, s) in offsets.iter().zip(&sums) {
        let phi = [d * d, *d, 1.0];
        for i in 0..3 {
            y[i] += phi[i] * s;
            for j in 0..3 {
                m[i][j] += phi[i] * phi[j];
            }
        }
    }
    let mat = nalgebra::Matrix3::from_fn(|i, j| m[i][j]);
    let sol = mat.lu().solve(&nalgebra::Vector3::from(y)).unwrap();
    let vertex = -sol[1] / (2.0 * sol[0]);
    eprintln!(
        "brighton residual yaw (parabola vertex) {vertex:.3} deg; a UTM reading would give +{gamma:.3}"
    );
    assert!(recon > 0.4, "{recon}");
    assert!(
        recon > flipped + 0.3 && recon > prior + 0.2,
        "{recon} {flipped} {prior}"
    );
    assert!(best.abs() <= 0.5, "best extra yaw {best}");
    assert!(
        sol[0] < 0.0 && vertex.abs() < 0.5 * gamma,
        "vertex {vertex}"
    );
}

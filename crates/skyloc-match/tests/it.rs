//! Real data: the 18 Brighton photos localised against ODM's orthophoto +
//! DSM from the images alone (no EXIF prior), scored against ODM's
//! photogrammetric camera poses through skyloc-metrics, and each pose
//! checked photometrically against the map (independent of keypoints).

use skyloc_core::camera::{BrownDistortion, FootprintParams, Intrinsics, ground_hit};
use skyloc_core::pose::Pose;
use skyloc_core::raster::GeoTransform;
use skyloc_core::testing::shared_data;
use skyloc_dataset::inputs::odm::{OdmParams, OdmSurvey};
use skyloc_io::raster::{Dsm, read_f32, read_u8};
use skyloc_match::gray::{self, Gray};
use skyloc_match::testing::{render_flat, texture};
use skyloc_match::{Elevation, LocateParams, MapImage, MapParams, locate};
use skyloc_metrics::pose::{position_error, rotation_error_deg};
use std::path::Path;

/// Frame pixels between the rays of the photometric check.
const NCC_STEP: u32 = 8;
/// Blur of the photo before the photometric check: the ortho's 0.5 m
/// pixel is about 7 photo pixels; this sigma brings the photo near it.
const NCC_BLUR: f32 = 3.5;

/// Normalised cross-correlation between the photo and the map picture
/// projected into it through `pose` (rays onto the DSM every
/// [`NCC_STEP`] pixels).
fn ncc_with_map(
    pose: &Pose,
    k: &Intrinsics,
    dist: &BrownDistortion,
    frame: &Gray,
    ortho: &Gray,
    geo: &GeoTransform,
    dsm: &Dsm,
) -> f64 {
    let params = FootprintParams {
        max_range: 500.0,
        step_fraction: 0.5,
    };
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for v in (NCC_STEP / 2..k.height).step_by(NCC_STEP as usize) {
        for u in (NCC_STEP / 2..k.width).step_by(NCC_STEP as usize) {
            let px = [f64::from(u) + 0.5, f64::from(v) + 0.5];
            let ideal = dist.undistort_pixel(k, px).unwrap_or(px);
            let Ok(Some(hit)) = ground_hit(pose, k, ideal, dsm, &params) else {
                continue;
            };
            let Some([c, r]) = geo.map_to_pixel(hit[0], hit[1]) else {
                continue;
            };
            if c < 0.0 || r < 0.0 || c >= ortho.width as f64 || r >= ortho.height as f64 {
                continue;
            }
            a.push(f64::from(frame.sample(u as f32, v as f32)));
            b.push(f64::from(ortho.sample((c - 0.5) as f32, (r - 0.5) as f32)));
        }
    }
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(&b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = a.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = b.iter().map(|y| (y - mb).powi(2)).sum();
    cov / (va * vb).sqrt()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

#[test]
fn brighton_photos_localise_from_images_alone() {
    let Some(dir) = shared_data("brighton") else {
        return;
    };
    let (flight, _) = OdmSurvey::open(&dir, &OdmParams::default()).unwrap();
    let ortho = read_u8(Path::new(&flight.map.ortho[0])).unwrap();
    let dsm = read_f32(Path::new(&flight.map.dsm[0])).unwrap();
    let dsm_model = Dsm::new(dsm.clone());
    let (ortho_gray, _) = gray::from_raster(&ortho).unwrap();
    let geo = ortho.geo.unwrap();
    let map = MapImage::new(&ortho, &Elevation::Surface(dsm), &MapParams::default()).unwrap();
    eprintln!(
        "map: {} keypoints, {} lifted",
        map.detected,
        map.features.len()
    );
    let params = LocateParams::default();
    let (mut errors, mut rotations, mut ncc_better) = (Vec::new(), Vec::new(), 0);
    for frame in &flight.frames {
        let image = read_u8(Path::new(&frame.image)).unwrap();
        let k = flight.intrinsics(frame).unwrap();
        let dist = flight.cameras[&frame.camera].distortion();
        let res = locate(&image, &k, &dist, &map, &params).unwrap();
        let gt = frame.pose().unwrap();
        let Some(p) = &res.pose else {
            let why = res.failure.map(|f| f.to_string()).unwrap_or_default();
            eprintln!("{}: not localised: {why}", frame.name);
            // A failure names its reason.
            assert!(!why.is_empty());
            continue;
        };
        let (e, r) = (position_error(&gt, p), rotation_error_deg(&gt, p));
        let fg = gray::blur(&gray::from_raster(&image).unwrap().0, NCC_BLUR);
        let ncc_est = ncc_with_map(p, &k, &dist, &fg, &ortho_gray, &geo, &dsm_model);
        let ncc_gt = ncc_with_map(&gt, &k, &dist, &fg, &ortho_gray, &geo, &dsm_model);
        eprintln!(
            "{}: {} matches, {} inliers, {:.2} px, sigma {:.2} m: error {e:.2} m, {r:.2} deg; photo-map NCC {ncc_est:.3} (ground truth {ncc_gt:.3})",
            frame.name, res.matches, res.inliers, res.rmse_px, res.position_sigma
        );
        // No wrong pose: a localised frame is within a few metres.
        assert!(e < 3.0 && r < 3.0, "{}: {e:.2} m, {r:.2} deg", frame.name);
        assert!(res.inliers >= params.min_inliers);
        if ncc_est >= ncc_gt {
            ncc_better += 1;
        }
        errors.push(e);
        rotations.push(r);
    }
    let n = errors.len();
    let (mp, mr) = (median(errors), median(rotations));
    eprintln!(
        "localised {n}/18, median {mp:.2} m / {mr:.2} deg; the map agrees better with our pose than with ODM's in {ncc_better} of {n}"
    );
    // Measured 2026-12-22 (docs/MATCH.md): 12/18, 1.32 m, 0.90 deg.
    assert!(n >= 12, "{n} of 18 localised");
    assert!(mp < 1.5 && mr < 1.2, "median {mp:.2} m, {mr:.2} deg");
    assert!(ncc_better * 4 >= n * 3, "{ncc_better} of {n}");
}

#[test]
fn synthetic_views_localise_to_centimetres_at_any_heading_and_a_4x_scale_gap() {
    use skyloc_core::pose::EulerConvention;
    // A 1 m/px map in a local metric frame (no CRS).
    let mut ortho = texture(480, 480, 17);
    ortho.geo = Some(GeoTransform::north_up(1000.0, 2000.0, 1.0, 1.0));
    let map = MapImage::new(&ortho, &Elevation::Constant(0.0), &MapParams::default()).unwrap();
    // 640 x 480 frames at 0.25 m/px (a 4x gap): f = 400 px at 100 m.
    let k = Intrinsics::new(640, 480, 400.0, 400.0, 320.0, 240.0).unwrap();
    let params = LocateParams::default();
    let views = [
        (0.0, 0.0, 0.0),
        (130.0, 5.0, -3.0),
        (-70.0, -8.0, 4.0),
        (200.0, 2.0, 6.0),
    ];
    for (i, (yaw, pitch, roll)) in views.into_iter().enumerate() {
        let centre = [1200.0 + 15.0 * i as f64, 1760.0 + 10.0 * i as f64, 100.0];
        let angles = EulerConvention::YawPitchRoll {
            yaw,
            pitch: pitch - 90.0,
            roll,
        };
        let pose = Pose::from_euler(&angles, centre).unwrap();
        let frame = render_flat(&ortho, &pose, &k, 0.0).unwrap();
        let res = locate(&frame, &k, &BrownDistortion::default(), &map, &params).unwrap();
        let est = res
            .pose
            .unwrap_or_else(|| panic!("view {i}: {:?}", res.failure));
        let (e, r) = (position_error(&pose, &est), rotation_error_deg(&pose, &est));
        eprintln!(
            "view {i}: yaw {yaw}: {} inliers, {e:.3} m, {r:.3} deg",
            res.inliers
        );
        assert!(e < 0.3 && r < 0.2, "view {i}: {e} m, {r} deg");
    }
    // A frame of another texture does not localise, and says why.
    let other = texture(640, 480, 99);
    let res = locate(&other, &k, &BrownDistortion::default(), &map, &params).unwrap();
    assert!(
        res.pose.is_none() && res.failure.is_some(),
        "{:?}",
        res.failure
    );
    // Intrinsics that do not fit the frame are an error.
    let small = Intrinsics::new(320, 240, 200.0, 200.0, 160.0, 120.0).unwrap();
    assert!(locate(&other, &small, &BrownDistortion::default(), &map, &params).is_err());
}

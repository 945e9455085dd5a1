//! `cargo run --release -p skyloc-match --example bench_match -- OUT_DIR
//! [REPEAT]`: time and score skyloc-match on two cases, and write the
//! inputs so that `benches/opencv_peer.py` runs OpenCV on the same files
//! (`cargo xtask bench match` drives both and prints one table).
//!
//! * `autzen`: a 1024 x 768 view (1 ft/px, 35 degrees heading, 5 degrees
//!   tilt) rendered from the real Autzen orthophoto, against a 1024 x 1024
//!   map window of the same ortho at 2 ft/px (a 2x scale gap), flat ground;
//!   exact ground truth.
//! * `brighton`: the 18 real photos against ODM's orthophoto + DSM, scored
//!   against ODM's camera poses.
//!
//! Prints one JSON object per line (`impl`, `case`, `threads`, times in
//! ms, `localised`, median errors). Threads: `RAYON_NUM_THREADS`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a benchmark driver: failing loudly is the point

use skyloc_core::camera::{BrownDistortion, Intrinsics};
use skyloc_core::pose::{EulerConvention, Pose};
use skyloc_core::raster::{GeoTransform, Raster};
use skyloc_core::testing::shared_data;
use skyloc_dataset::inputs::odm::{OdmParams, OdmSurvey};
use skyloc_io::raster::{read_f32, read_u8};
use skyloc_match::testing::render_flat;
use skyloc_match::{
    Elevation, LocateParams, MapImage, MapParams, MinimalSolver, frame_features, locate_features,
};
use skyloc_metrics::pose::{position_error, rotation_error_deg};
use std::path::Path;
use std::time::Instant;

/// Side of the full-resolution crop of the Autzen ortho (pixels, 1 ft).
const CROP: usize = 2048;
/// The map window is the crop shrunk by this factor.
const MAP_SHRINK: usize = 2;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    v[v.len() / 2]
}

fn threads() -> usize {
    rayon::current_num_threads()
}

/// Box-filter shrink by an integer factor (every band), georeference kept.
fn shrink(r: &Raster<u8>, f: usize) -> Raster<u8> {
    let (w, h, b) = (r.width / f, r.height / f, r.bands);
    let mut data = vec![0u8; w * h * b];
    for y in 0..h {
        for x in 0..w {
            for k in 0..b {
                let mut s = 0u32;
                for dy in 0..f {
                    for dx in 0..f {
                        s += u32::from(r.data[((y * f + dy) * r.width + x * f + dx) * b + k]);
                    }
                }
                data[(y * w + x) * b + k] = (s as f64 / (f * f) as f64).round() as u8;
            }
        }
    }
    let geo = r.geo.map(|g| {
        let [x0, a, bb, y0, c, d] = g.coeffs;
        let ff = f as f64;
        GeoTransform {
            coeffs: [x0, a * ff, bb * ff, y0, c * ff, d * ff],
        }
    });
    Raster {
        width: w,
        height: h,
        bands: b,
        data,
        geo,
        crs: r.crs.clone(),
        nodata: None,
    }
}

fn save_png(path: &Path, r: &Raster<u8>) {
    let img = match r.bands {
        1 => image::DynamicImage::ImageLuma8(
            image::GrayImage::from_raw(r.width as u32, r.height as u32, r.data.clone()).unwrap(),
        ),
        3 => image::DynamicImage::ImageRgb8(
            image::RgbImage::from_raw(r.width as u32, r.height as u32, r.data.clone()).unwrap(),
        ),
        _ => panic!("{} bands", r.bands),
    };
    img.save(path).unwrap();
}

fn camera_json(k: &Intrinsics, d: &BrownDistortion) -> serde_json::Value {
    serde_json::json!({"width": k.width, "height": k.height, "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "k1": d.k1, "k2": d.k2})
}

fn pose_json(p: &Pose) -> serde_json::Value {
    serde_json::json!({"centre": p.camera_center(), "r": p.rotation_matrix()})
}

fn autzen(out: &Path, repeat: usize, solver: MinimalSolver) -> Option<serde_json::Value> {
    let dir = shared_data("autzen")?;
    let ortho = read_u8(dir.join("autzen.jpg")).unwrap();
    let (c0, r0) = ((ortho.width - CROP) / 2, (ortho.height - CROP) / 2);
    let mut crop = ortho.window(c0, r0, CROP, CROP).unwrap();
    crop.crs = None;
    let map = shrink(&crop, MAP_SHRINK);
    let centre_px = [CROP as f64 / 2.0 + 60.0, CROP as f64 / 2.0 - 40.0];
    let [x, y] = crop.geo.unwrap().pixel_to_map(centre_px[0], centre_px[1]);
    let k = Intrinsics::new(1024, 768, 900.0, 900.0, 512.0, 384.0).unwrap();
    let angles = EulerConvention::YawPitchRoll {
        yaw: 35.0,
        pitch: -85.0,
        roll: 2.0,
    };
    let truth = Pose::from_euler(&angles, [x, y, 900.0]).unwrap();
    let frame = render_flat(&crop, &truth, &k, 0.0).unwrap();
    let dist = BrownDistortion::default();
    save_png(&out.join("autzen_frame.png"), &frame);
    save_png(&out.join("autzen_map.png"), &map);
    skyloc_io::raster::worldfile::write_world_file(&out.join("autzen_map.pgw"), &map.geo.unwrap())
        .unwrap();
    let mut params = LocateParams::default();
    params.ransac.solver = solver;
    let (mut t_map, mut t_det, mut t_pose) = (Vec::new(), Vec::new(), Vec::new());
    let mut last = None;
    for _ in 0..repeat {
        let t = Instant::now();
        let m = MapImage::new(&map, &Elevation::Constant(0.0), &MapParams::default()).unwrap();
        t_map.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let f = frame_features(&frame, &params).unwrap();
        t_det.push(t.elapsed().as_secs_f64() * 1e3);
        let t = Instant::now();
        let r = locate_features(&f, &k, &dist, &m, &params).unwrap();
        t_pose.push(t.elapsed().as_secs_f64() * 1e3);
        last = Some(r);
    }
    let r = last.unwrap();
    let (e, a) = match &r.pose {
        Some(p) => (position_error(&truth, p), rotation_error_deg(&truth, p)),
        None => (f64::INFINITY, f64::INFINITY),
    };
    let (tm, td, tp) = (median(t_map), median(t_det), median(t_pose));
    println!(
        "{}",
        serde_json::json!({"impl": label(solver), "case": "autzen", "threads": threads(), "map_ms": tm, "frame_detect_ms": td,
            "match_pose_ms": tp, "frame_ms": td + tp, "total_ms": tm + td + tp, "localised": format!("{}/1", u8::from(r.pose.is_some())),
            "inliers": r.inliers, "median_error": e, "median_deg": a, "units": "ft"})
    );
    Some(serde_json::json!({
        "name": "autzen", "units": "ft", "map": out.join("autzen_map.png"), "geo": map.geo.unwrap().coeffs,
        "ground_z": 0.0, "frames": [{"image": out.join("autzen_frame.png"), "camera": camera_json(&k, &dist), "truth": pose_json(&truth)}]
    }))
}

fn brighton(out: &Path, repeat: usize, solver: MinimalSolver) -> Option<serde_json::Value> {
    let dir = shared_data("brighton")?;
    let (flight, _) = OdmSurvey::open(&dir, &OdmParams::default()).unwrap();
    let ortho = read_u8(&flight.map.ortho[0]).unwrap();
    let dsm = read_f32(&flight.map.dsm[0]).unwrap();
    // The DSM for the peer: raw little-endian f32 rows, nodata as NaN.
    let raw: Vec<u8> = dsm
        .data
        .iter()
        .flat_map(|z| (if dsm.is_valid(*z) { *z } else { f32::NAN }).to_le_bytes())
        .collect();
    std::fs::write(out.join("brighton_dsm.f32"), raw).unwrap();
    let mut params = LocateParams::default();
    params.ransac.solver = solver;
    let (mut t_map, mut t_frame, mut errs, mut rots) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut localised = 0;
    let mut frames = Vec::new();
    for rep in 0..repeat {
        let t = Instant::now();
        let m = MapImage::new(
            &ortho,
            &Elevation::Surface(dsm.clone()),
            &MapParams::default(),
        )
        .unwrap();
        t_map.push(t.elapsed().as_secs_f64() * 1e3);
        for frame in &flight.frames {
            let image = read_u8(&frame.image).unwrap();
            let k = flight.intrinsics(frame).unwrap();
            let dist = flight.cameras[&frame.camera].distortion();
            let t = Instant::now();
            let f = frame_features(&image, &params).unwrap();
            let r = locate_features(&f, &k, &dist, &m, &params).unwrap();
            t_frame.push(t.elapsed().as_secs_f64() * 1e3);
            let gt = frame.pose().unwrap();
            if rep == 0 {
                frames.push(serde_json::json!({"image": frame.image, "camera": camera_json(&k, &dist), "truth": pose_json(&gt)}));
                if let Some(p) = &r.pose {
                    localised += 1;
                    errs.push(position_error(&gt, p));
                    rots.push(rotation_error_deg(&gt, p));
                }
            }
        }
    }
    let n = flight.frames.len();
    println!(
        "{}",
        serde_json::json!({"impl": label(solver), "case": "brighton", "threads": threads(), "map_ms": median(t_map),
            "frame_ms": median(t_frame), "localised": format!("{localised}/{n}"),
            "median_error": median(errs), "median_deg": median(rots), "units": "m"})
    );
    Some(serde_json::json!({
        "name": "brighton", "units": "m", "map": flight.map.ortho[0], "geo": ortho.geo.unwrap().coeffs,
        "dsm": out.join("brighton_dsm.f32"), "dsm_size": [dsm.width, dsm.height], "dsm_geo": dsm.geo.unwrap().coeffs,
        "frames": frames
    }))
}

/// The implementation's name in the table: plain `skyloc` for the default
/// solver.
fn label(solver: MinimalSolver) -> String {
    match solver {
        MinimalSolver::P3p => "skyloc".into(),
        MinimalSolver::Homography => "skyloc (homography)".into(),
        MinimalSolver::Auto => "skyloc (auto solver)".into(),
    }
}

/// Arguments: output folder, repeats, solvers (comma list of p3p,
/// homography, auto; default p3p).
fn main() {
    let mut args = std::env::args().skip(1);
    let out = std::path::PathBuf::from(args.next().unwrap_or_else(|| "target/match-bench".into()));
    let repeat: usize = args.next().map_or(3, |s| s.parse().expect("REPEAT"));
    let solvers: Vec<MinimalSolver> = args.next().map_or_else(
        || vec![MinimalSolver::P3p],
        |s| {
            s.split(',')
                .map(|w| {
                    serde_json::from_value(serde_json::json!(w))
                        .expect("SOLVERS: p3p,homography,auto")
                })
                .collect()
        },
    );
    std::fs::create_dir_all(&out).unwrap();
    let mut cases: Vec<serde_json::Value> = Vec::new();
    for (i, solver) in solvers.iter().enumerate() {
        let these: Vec<serde_json::Value> = [
            autzen(&out, repeat, *solver),
            brighton(&out, repeat, *solver),
        ]
        .into_iter()
        .flatten()
        .collect();
        if i == 0 {
            cases = these;
        }
    }
    let text = serde_json::to_string_pretty(&serde_json::json!({"cases": cases})).unwrap();
    std::fs::write(out.join("cases.json"), text).unwrap();
}

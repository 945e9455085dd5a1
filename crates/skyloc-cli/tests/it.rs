//! End-to-end tests of the `skyloc` binary.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test code: failing loudly is the point

use std::path::Path;
use std::process::{Command, Output};

fn skyloc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_skyloc"))
        .args(args)
        .output()
        .expect("run skyloc")
}

fn info_json(path: &Path) -> serde_json::Value {
    let out = skyloc(&["info", "--json", path.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "skyloc info failed on {}: {}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(
        text.trim().lines().count(),
        1,
        "one JSON object on one line"
    );
    serde_json::from_str(&text).unwrap()
}

fn shared(rel: &str) -> Option<std::path::PathBuf> {
    skyloc_core::testing::shared_data(rel)
}

#[test]
fn generate_then_info_json_has_required_keys() {
    let dir = tempfile::tempdir().unwrap();
    let ply = dir.path().join("t.ply");
    let out = skyloc(&[
        "generate",
        "cloud",
        "-o",
        ply.to_str().unwrap(),
        "--points",
        "5000",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v = info_json(&ply);
    assert_eq!(v["kind"], "point_cloud");
    assert_eq!(v["count"], 5000);
    assert!(v["crs"].is_null());
    let min = v["bounds"]["min"].as_array().unwrap();
    let max = v["bounds"]["max"].as_array().unwrap();
    assert_eq!(min.len(), 3);
    for k in 0..3 {
        assert!(min[k].as_f64().unwrap() <= max[k].as_f64().unwrap());
    }
    // Text mode works too.
    let out = skyloc(&["info", ply.to_str().unwrap()]);
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("5000"));
}

#[test]
fn convert_round_trips_counts() {
    let dir = tempfile::tempdir().unwrap();
    let ply = dir.path().join("a.ply");
    let pcd = dir.path().join("a.pcd");
    let xyz = dir.path().join("a.xyz");
    let npy = dir.path().join("a.npy");
    assert!(
        skyloc(&[
            "generate",
            "cloud",
            "-o",
            ply.to_str().unwrap(),
            "--points",
            "777"
        ])
        .status
        .success()
    );
    for target in [&pcd, &xyz, &npy] {
        let out = skyloc(&["convert", ply.to_str().unwrap(), target.to_str().unwrap()]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert_eq!(info_json(target)["count"], 777);
    }
}

#[test]
fn bad_input_exits_2_with_one_line_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let cases: Vec<(std::path::PathBuf, &[u8])> = vec![
        (dir.path().join("broken.ply"), b"ply\nformat binary_little_endian 1.0\nelement vertex 10\nproperty float x\nend_header\n\x00\x01"),
        (dir.path().join("broken.pcd"), b"# .PCD v0.7\nFIELDS x y z\n"),
        (dir.path().join("broken.las"), b"LASF\x00\x00\x00"),
        (dir.path().join("broken.tif"), b"II*\x00\xff\xff\xff\xff"),
        (dir.path().join("unknown.abc"), b"hello"),
    ];
    for (path, bytes) in &cases {
        std::fs::write(path, bytes).unwrap();
        let out = skyloc(&["info", path.to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(2), "{}", path.display());
        let err = String::from_utf8(out.stderr).unwrap();
        assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
        assert!(
            err.contains(path.file_name().unwrap().to_str().unwrap()),
            "{err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
    let missing = dir.path().join("missing.ply");
    let out = skyloc(&["info", missing.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn real_files_info() {
    let expect = [
        ("pcl/bun0.pcd", 397u64),
        ("pcl/bun4.pcd", 361),
        ("pcl/milk_color.pcd", 13_704),
        ("autzen/autzen_trim.las", 110_000),
        ("autzen/autzen_trim.laz", 110_000),
        ("laspy/append-bug.laz", 37_805),
    ];
    for (rel, count) in expect {
        let Some(p) = shared(rel) else { return };
        let v = info_json(&p);
        assert_eq!(v["kind"], "point_cloud", "{rel}");
        assert_eq!(v["count"], count, "{rel}");
    }
    if let Some(p) = shared("rasterio/RGB.byte.tif") {
        let v = info_json(&p);
        assert_eq!(v["kind"], "raster");
        assert_eq!(v["count"], 791 * 718 * 3);
        assert_eq!(v["epsg"], 32618);
        assert!(v["crs"].as_str().unwrap().contains("32618"));
    }
    if let Some(p) = shared("autzen/autzen.jpg") {
        let v = info_json(&p);
        assert_eq!(v["kind"], "raster");
        assert_eq!(v["georeferenced"], true);
        assert_eq!(v["shape"][0], 3248);
        assert_eq!(v["shape"][1], 4385);
    }
    if let Some(p) = shared("brighton/odm/dsm.tif") {
        let v = info_json(&p);
        assert_eq!(v["epsg"], 32615);
        assert_eq!(v["sample_type"], "f32");
    }
}

#[test]
fn register_self_is_identity_and_writes_t_json() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.ply");
    let t = dir.path().join("T.json");
    let aligned = dir.path().join("aligned.pcd");
    assert!(
        skyloc(&[
            "generate",
            "cloud",
            "-o",
            a.to_str().unwrap(),
            "--points",
            "4000"
        ])
        .status
        .success()
    );
    for method in ["point", "plane", "gicp"] {
        let out = skyloc(&[
            "register",
            a.to_str().unwrap(),
            a.to_str().unwrap(),
            "--method",
            method,
            "-o",
            t.to_str().unwrap(),
            "--aligned",
            aligned.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&t).unwrap()).unwrap();
        for i in 0..4 {
            for j in 0..4 {
                let expect = if i == j { 1.0 } else { 0.0 };
                let got = v["matrix"][i][j].as_f64().unwrap();
                assert!((got - expect).abs() < 1e-6, "{method}: m[{i}][{j}] = {got}");
            }
        }
        assert!(v["result"]["fitness"].as_f64().unwrap() > 0.99, "{method}");
        assert_eq!(v["result"]["converged"], true, "{method}");
        assert_eq!(info_json(&aligned)["count"], 4000);
        // The written transform is accepted as --init.
        let out = skyloc(&[
            "register",
            a.to_str().unwrap(),
            a.to_str().unwrap(),
            "--init",
            t.to_str().unwrap(),
            "-o",
            t.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let merged = dir.path().join("merged.ply");
    let out = skyloc(&[
        "merge",
        a.to_str().unwrap(),
        a.to_str().unwrap(),
        "--transform",
        t.to_str().unwrap(),
        "-o",
        merged.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(info_json(&merged)["count"], 8000);
}

#[test]
fn register_bad_input_exits_2() {
    let dir = tempfile::tempdir().unwrap();
    let tiny = dir.path().join("tiny.xyz");
    std::fs::write(&tiny, "0 0 0\n1 0 0\n").unwrap();
    let bad_t = dir.path().join("bad.json");
    std::fs::write(&bad_t, "{\"matrix\": 3}").unwrap();
    let t = dir.path().join("T.json");
    let out = skyloc(&[
        "register",
        tiny.to_str().unwrap(),
        tiny.to_str().unwrap(),
        "-o",
        t.to_str().unwrap(),
    ]);
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!t.exists(), "no output on failure");
    let out = skyloc(&[
        "register",
        tiny.to_str().unwrap(),
        tiny.to_str().unwrap(),
        "--init",
        bad_t.to_str().unwrap(),
        "-o",
        t.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.json"), "{err}");
}

#[test]
fn register_bunny_scans_globally() {
    let (Some(a), Some(b)) = (shared("pcl/bun0.pcd"), shared("pcl/bun4.pcd")) else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let t = dir.path().join("T.json");
    let out = skyloc(&[
        "register",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--global",
        "--voxel",
        "0.005",
        "--max-distance",
        "0.01",
        "-o",
        t.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&t).unwrap()).unwrap();
    assert!(v["result"]["fitness"].as_f64().unwrap() > 0.8, "{v}");
    assert!(v["result"]["inlier_rmse"].as_f64().unwrap() < 0.005, "{v}");
}

// ===================================================================
// skyloc eval (helper branch `eval`): end-to-end through the binary.
// ===================================================================

#[test]
fn eval_retrieval_tiny_set_known_r1_json() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let npy = |path: &Path, rows: usize, data: &[f32]| {
        skyloc_metrics::retrieval::io::write_npy_f32(path, rows, 2, data).unwrap();
    };
    std::fs::write(p("g.txt"), "7_0_0_0.png\n7_0_1_0.png\n").unwrap();
    npy(&p("g.npy"), 2, &[1.0, 0.0, 0.0, 1.0]);
    std::fs::write(p("q.txt"), "qa\nqb\n").unwrap();
    // qa matches its positive; qb is closer to the wrong tile: R@1 = 50.
    npy(&p("q.npy"), 2, &[1.0, 0.1, 0.9, 0.2]);
    std::fs::write(
        p("t.json"),
        r#"[{"drone_img_name":"qa","drone_loc_x_y":[43.2,43.2],"pair_pos_sate_img_list":["7_0_0_0.png"]},
            {"drone_img_name":"qb","drone_loc_x_y":[129.6,43.2],"pair_pos_sate_img_list":["7_0_1_0.png"]}]"#,
    )
    .unwrap();
    let out_dir = p("report");
    let out = skyloc(&[
        "eval",
        "retrieval",
        "--pairs",
        p("t.json").to_str().unwrap(),
        "--query",
        p("q.npy").to_str().unwrap(),
        "--query-names",
        p("q.txt").to_str().unwrap(),
        "--gallery",
        p("g.npy").to_str().unwrap(),
        "--gallery-names",
        p("g.txt").to_str().unwrap(),
        "--json",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text.trim().lines().count(), 1);
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["all"]["recall"][0]["k"], 1);
    assert_eq!(v["all"]["recall"][0]["value"], 50.0);
    assert!(out_dir.join("report.md").is_file() && out_dir.join("recall_at_k.svg").is_file());
}

#[test]
fn eval_pose_malformed_line_exits_2_naming_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let gt = dir.path().join("gt.txt");
    let est = dir.path().join("est.txt");
    std::fs::write(&gt, "a 1 0 0 0 0 0 0\nb 1 0 0 0 1 0 0\n").unwrap();
    std::fs::write(&est, "a 1 0 0 0 0 0 0\nb 1 0 0 0 1 0\n").unwrap();
    let out = skyloc(&[
        "eval",
        "pose",
        "--gt",
        gt.to_str().unwrap(),
        "--est",
        est.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("est.txt:2:"), "{err}");
    assert!(out.stdout.is_empty(), "no partial report on stdout");
}

#[test]
fn embed_writes_unit_descriptors_and_names_and_rejects_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let imgs = dir.path().join("imgs");
    std::fs::create_dir(&imgs).unwrap();
    for (i, name) in ["b.png", "a.png"].iter().enumerate() {
        let img = image::RgbImage::from_fn(80, 60, |x, y| {
            image::Rgb([(x * 3) as u8, (y * 4) as u8, (40 * i) as u8])
        });
        img.save(imgs.join(name)).unwrap();
    }
    let out = dir.path().join("d.npy");
    let r = skyloc(&["embed", imgs.to_str().unwrap(), "-o", out.to_str().unwrap()]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let m = skyloc_metrics::retrieval::io::read_npy(&out).unwrap();
    assert_eq!((m.rows, m.cols), (2, 256));
    for row in m.data.chunks(256) {
        let n: f32 = row.iter().map(|v| v * v).sum();
        assert!((n - 1.0).abs() < 1e-4, "{n}");
    }
    // Names in row order (sorted file names).
    let names = std::fs::read_to_string(dir.path().join("d.txt")).unwrap();
    assert_eq!(names, "a.png\nb.png\n");
    // Retrieval of the images against themselves: each is its own top-1.
    let ranked = dir.path().join("ranked.txt");
    let r = skyloc(&[
        "retrieve",
        out.to_str().unwrap(),
        out.to_str().unwrap(),
        "-k",
        "2",
        "-o",
        ranked.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let lists = std::fs::read_to_string(&ranked).unwrap();
    assert_eq!(lists, "a.png a.png b.png\nb.png b.png a.png\n");
    // A corrupt image and a missing folder: exit 2, one line naming it.
    let bad = dir.path().join("bad.png");
    std::fs::write(&bad, b"\x89PNG broken").unwrap();
    for p in [bad, dir.path().join("missing")] {
        let r = skyloc(&["embed", p.to_str().unwrap(), "-o", out.to_str().unwrap()]);
        assert_eq!(r.status.code(), Some(2), "{}", p.display());
        let err = String::from_utf8(r.stderr).unwrap();
        assert!(
            err.contains(p.file_name().unwrap().to_str().unwrap()),
            "{err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
}

#[test]
fn localize_writes_poses_and_a_report_and_names_a_bad_map() {
    let dir = tempfile::tempdir().unwrap();
    let map = dir.path().join("map");
    std::fs::create_dir_all(map.join("satellite")).unwrap();
    for name in ["a.png", "b.png"] {
        image::RgbImage::from_fn(64, 64, |x, y| {
            image::Rgb([(x * 4) as u8, (y * 4) as u8, 90])
        })
        .save(map.join("satellite").join(name))
        .unwrap();
    }
    std::fs::write(
        map.join("tiles.json"),
        r#"{"tiles": [{"name": "a.png", "bounds": [[0, 0], [1500, 3000]]},
                      {"name": "b.png", "bounds": [[1500, 0], [3000, 3000]]}]}"#,
    )
    .unwrap();
    let img = dir.path().join("frame.png");
    image::RgbImage::from_fn(128, 96, |x, y| {
        image::Rgb([(x * 2) as u8, (y * 2) as u8, 60])
    })
    .save(&img)
    .unwrap();
    let out = dir.path().join("poses.txt");
    let plots = dir.path().join("plots");
    let r = skyloc(&[
        "localize",
        img.to_str().unwrap(),
        "--map",
        map.to_str().unwrap(),
        "--no-icp",
        "-o",
        out.to_str().unwrap(),
        "--plots",
        plots.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    // Plain images have no ground truth: the trajectory (one estimate over
    // the map) and the confidence, no error plots.
    let track = std::fs::read_to_string(plots.join("trajectory.svg")).unwrap();
    assert!(
        track.contains("href=\"data:image/jpeg;base64,") && track.contains("estimate"),
        "{track}"
    );
    assert!(!track.contains("ground truth"), "{track}");
    assert!(plots.join("map.png").exists());
    assert!(plots.join("confidence.png").exists());
    assert!(!plots.join("errors.svg").exists());
    let text = std::fs::read_to_string(&out).unwrap();
    let fields: Vec<&str> = text.split_whitespace().collect();
    assert_eq!(fields.len(), 8, "{text}");
    assert_eq!(fields[0], "frame");
    let q: Vec<f64> = fields[1..5].iter().map(|v| v.parse().unwrap()).collect();
    assert!((q.iter().map(|v| v * v).sum::<f64>() - 1.0).abs() < 1e-9);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(report["localised"], 1);
    assert!(report["frames_detail"][0]["tile"].is_string());
    let shipped = report["retrieval_model"].clone();
    assert!(shipped["label"].as_str().unwrap().contains("shipped"));
    // The shipped model's folder is a `skyloc train features` run folder:
    // through --features-run it gives the same model (digest). Without
    // --views a run's model has no rendered-view database (the shipped one
    // holds the shipped model's descriptors), so the poses are those of
    // --no-views with the shipped model.
    let run_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../skyloc-features/model");
    // A new folder for the output is made.
    let out_nv = dir.path().join("new/poses-no-views.txt");
    let r = skyloc(&[
        "localize",
        img.to_str().unwrap(),
        "--map",
        map.to_str().unwrap(),
        "--no-icp",
        "--no-views",
        "-o",
        out_nv.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let out2 = dir.path().join("poses-run.txt");
    let r = skyloc(&[
        "localize",
        img.to_str().unwrap(),
        "--map",
        map.to_str().unwrap(),
        "--no-icp",
        "--features-run",
        run_dir.to_str().unwrap(),
        "-o",
        out2.to_str().unwrap(),
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(String::from_utf8_lossy(&r.stderr).contains("--features-run without --views"));
    assert_eq!(
        std::fs::read_to_string(&out2).unwrap(),
        std::fs::read_to_string(&out_nv).unwrap()
    );
    let report2: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out2.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(report2["retrieval_model"]["digest"], shipped["digest"]);
    assert!(
        report2["retrieval_model"]["label"]
            .as_str()
            .unwrap()
            .contains("--features-run")
    );
    // A run folder without config.json: exit 2, naming the file.
    let r = skyloc(&[
        "localize",
        img.to_str().unwrap(),
        "--map",
        map.to_str().unwrap(),
        "--no-icp",
        "--features-run",
        dir.path().to_str().unwrap(),
        "-o",
        out2.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8(r.stderr).unwrap();
    assert!(
        err.contains("config.json") && !err.contains("panicked"),
        "{err}"
    );
    // ICP asked for on plain images: not localised, with the reason.
    let r = skyloc(&[
        "localize",
        img.to_str().unwrap(),
        "--map",
        map.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(r.status.success());
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.with_extension("json")).unwrap())
            .unwrap();
    assert_eq!(report["localised"], 0);
    assert!(
        report["frames_detail"][0]["reason"]
            .as_str()
            .unwrap()
            .contains("depth")
    );
    // A plots folder that cannot be made (a file is in the way): exit 2
    // before any work, naming the folder.
    let blocked = img.join("plots");
    let r = skyloc(&[
        "localize",
        img.to_str().unwrap(),
        "--map",
        map.to_str().unwrap(),
        "--no-icp",
        "-o",
        dir.path().join("unwritten.txt").to_str().unwrap(),
        "--plots",
        blocked.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8(r.stderr).unwrap();
    assert!(
        err.contains("--plots") && !err.contains("panicked"),
        "{err}"
    );
    assert!(!dir.path().join("unwritten.txt").exists());
    // A map folder without tiles.json: exit 2, naming the file.
    std::fs::remove_file(map.join("tiles.json")).unwrap();
    let r = skyloc(&[
        "localize",
        img.to_str().unwrap(),
        "--map",
        map.to_str().unwrap(),
        "--no-icp",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8(r.stderr).unwrap();
    assert!(
        err.contains("tiles.json") && !err.contains("panicked"),
        "{err}"
    );
}

fn skyloc_ok(args: &[&str]) {
    let r = skyloc(args);
    assert!(
        r.status.success(),
        "skyloc {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&r.stderr)
    );
}

#[cfg(not(feature = "rerun"))]
#[test]
fn report_rerun_without_the_feature_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_skyloc"))
        .args(["report", "-o"])
        .arg(dir.path().join("r"))
        .args(["--flight", "no-flight", "--map", "no-map", "--rerun"])
        .arg(dir.path().join("out.rrd"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--features rerun"), "{err}");
    assert!(!dir.path().join("r").exists());
}

/// `skyloc sim priors` on a flight: without drift, the flight's own
/// priors (same model, same seed); with `--drift 300 --no-noise`, truth
/// moved horizontally by 300 m x (t - t0) / (t1 - t0); `localize --priors`
/// with `--from-prior --no-icp` returns them bit for bit; a frame missing
/// from the file is named (exit 2).
fn sim_priors_reproduce_the_flight_and_drift_to_their_bound(flight: &str, dir: &Path) {
    let flight_json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(Path::new(flight).join("flight.json")).unwrap(),
    )
    .unwrap();
    let frames = flight_json["frames"].as_array().unwrap();
    let nums = |v: &serde_json::Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let read = |path: &Path| -> Vec<(String, Vec<f64>)> {
        std::fs::read_to_string(path)
            .unwrap()
            .lines()
            .map(|l| {
                let f: Vec<&str> = l.split_whitespace().collect();
                (
                    f[0].to_owned(),
                    f[1..].iter().map(|v| v.parse().unwrap()).collect(),
                )
            })
            .collect()
    };
    let centre = |v: &[f64]| {
        let q = skyloc_core::pose::Quat::new(v[0], v[1], v[2], v[3]).unwrap();
        skyloc_core::pose::Pose::new(q, [v[4], v[5], v[6]]).camera_center()
    };
    let plain = dir.join("priors.txt");
    skyloc_ok(&["sim", "priors", flight, "-o", plain.to_str().unwrap()]);
    let lines = read(&plain);
    assert_eq!(lines.len(), frames.len());
    for ((name, v), f) in lines.iter().zip(frames) {
        assert_eq!(name, f["name"].as_str().unwrap());
        let mut want = nums(&f["prior"]["q_wxyz"]);
        want.extend(nums(&f["prior"]["t"]));
        assert!(
            v.iter().zip(&want).all(|(a, b)| (a - b).abs() < 1e-6),
            "{name}"
        );
    }
    let drifted = dir.join("drift.txt");
    skyloc_ok(&[
        "sim",
        "priors",
        flight,
        "-o",
        drifted.to_str().unwrap(),
        "--drift",
        "300",
        "--no-noise",
    ]);
    let times: Vec<f64> = frames
        .iter()
        .map(|f| f["timestamp"].as_f64().unwrap())
        .collect();
    let (t0, t1) = (times[0], times[times.len() - 1]);
    for ((name, v), (f, t)) in read(&drifted).iter().zip(frames.iter().zip(&times)) {
        let mut truth = nums(&f["pose"]["q_wxyz"]);
        truth.extend(nums(&f["pose"]["t"]));
        let (a, b) = (centre(&truth), centre(v));
        let r = (a[0] - b[0]).hypot(a[1] - b[1]);
        assert!(
            (r - 300.0 * (t - t0) / (t1 - t0)).abs() < 1e-6,
            "{name}: {r}"
        );
        assert!((a[2] - b[2]).abs() < 1e-6);
    }
    // The priors file feeds localize: from the prior without ICP or
    // matching, the output is the prior itself.
    let out = dir.join("from-priors.txt");
    let args = |priors: &Path| -> Vec<String> {
        [
            "localize",
            flight,
            "--map",
            &dir.join("ds").to_string_lossy(),
            "--from-prior",
            "--no-icp",
            "--no-match",
            "--priors",
            &priors.to_string_lossy(),
            "-o",
            &out.to_string_lossy(),
        ]
        .iter()
        .map(|s| (*s).to_owned())
        .collect()
    };
    let a = args(&drifted);
    skyloc_ok(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(
        std::fs::read_to_string(&out).unwrap(),
        std::fs::read_to_string(&drifted).unwrap()
    );
    let short = dir.join("short.txt");
    let text = std::fs::read_to_string(&drifted).unwrap();
    std::fs::write(
        &short,
        text.lines()
            .skip(1)
            .map(|l| format!("{l}\n"))
            .collect::<String>(),
    )
    .unwrap();
    let a = args(&short);
    let r = skyloc(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains("short.txt") && err.contains(frames[0]["name"].as_str().unwrap()),
        "{err}"
    );
}

/// `skyloc sim degrade` on a copy of a flight: a variant image per frame,
/// listed in flight.json, deterministic; a bad preset or chain exits 2 and
/// leaves flight.json as it was.
fn sim_degrade_adds_a_variant_to_every_frame(flight: &str, dir: &Path) {
    let copy = dir.join("flight-copy");
    std::fs::create_dir_all(&copy).unwrap();
    let status = Command::new("cp")
        .args(["-r", &format!("{flight}/."), copy.to_str().unwrap()])
        .status()
        .unwrap();
    assert!(status.success());
    let c = copy.to_str().unwrap();
    skyloc_ok(&[
        "sim",
        "degrade",
        c,
        "--variant",
        "autumn",
        "--preset",
        "appearance",
    ]);
    let read = || -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(copy.join("flight.json")).unwrap()).unwrap()
    };
    let v = read();
    let frames = v["frames"].as_array().unwrap();
    let mut first = Vec::new();
    for f in frames {
        let rel = f["variants"]["autumn"].as_str().unwrap();
        let bytes = std::fs::read(copy.join(rel)).unwrap();
        assert_ne!(
            bytes,
            std::fs::read(copy.join(f["image"].as_str().unwrap())).unwrap()
        );
        first.push(bytes);
    }
    skyloc_ok(&[
        "sim",
        "degrade",
        c,
        "--variant",
        "autumn",
        "--preset",
        "appearance",
    ]);
    for (f, b) in frames.iter().zip(&first) {
        let rel = f["variants"]["autumn"].as_str().unwrap();
        assert_eq!(
            &std::fs::read(copy.join(rel)).unwrap(),
            b,
            "not deterministic"
        );
    }
    let before = std::fs::read(copy.join("flight.json")).unwrap();
    for bad in [
        vec!["--preset", "monsoon"],
        vec!["--chain", r#"[{"kind":"season","saturation":-1}]"#],
        vec!["--chain", "not json"],
    ] {
        let mut a = vec!["sim", "degrade", c, "--variant", "bad"];
        a.extend(bad.iter().copied());
        let r = skyloc(&a);
        assert_eq!(r.status.code(), Some(2), "{bad:?}");
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(!err.contains("panicked"), "{err}");
    }
    assert_eq!(std::fs::read(copy.join("flight.json")).unwrap(), before);
    assert!(!copy.join("variants/bad").exists());
}

#[test]
fn report_of_a_small_flight_has_tables_figures_and_is_deterministic() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_string_lossy().into_owned();
    let (flight, ds, poses) = (p("flight"), p("ds"), p("poses.txt"));
    skyloc_ok(&[
        "sim",
        "flight",
        "-o",
        &flight,
        "--frames",
        "8",
        "--size-px",
        "128",
        "96",
    ]);
    skyloc_ok(&["dataset", "build", &flight, "-o", &ds, "--quiet"]);
    sim_priors_reproduce_the_flight_and_drift_to_their_bound(&flight, dir.path());
    sim_degrade_adds_a_variant_to_every_frame(&flight, dir.path());
    let plots = p("plots");
    skyloc_ok(&[
        "localize",
        &flight,
        "--map",
        &ds,
        "--dsm-from",
        &flight,
        "-o",
        &poses,
        "--plots",
        &plots,
    ]);
    // The flight has an ortho and a DSM: the matching stage ran on every
    // frame and says what it did.
    let run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p("poses.json")).unwrap()).unwrap();
    for f in run["frames_detail"].as_array().unwrap() {
        assert!(f["match"]["tried"].as_u64().unwrap() >= 1, "{f}");
        assert!(f["match"]["accepted"].is_boolean(), "{f}");
    }
    let method = run["evaluation"]["method"].as_str().unwrap();
    assert!(method.contains("match"), "{method}");
    // With the flight's ground truth: error segments in the trajectory and
    // the error plots.
    let track = std::fs::read_to_string(dir.path().join("plots/trajectory.svg")).unwrap();
    assert!(track.contains("ground truth") && track.contains("estimate"));
    assert!(track.contains("#ffff00"), "no error segments: {track}");
    for f in [
        "errors.svg",
        "errors.png",
        "error_cdf.svg",
        "confidence.svg",
    ] {
        assert!(dir.path().join("plots").join(f).exists(), "{f}");
    }
    let cdf = std::fs::read_to_string(dir.path().join("plots/error_cdf.svg")).unwrap();
    assert!(cdf.contains("Position error CDF"), "{cdf}");
    // Resume: a run that stops at a broken image leaves its checkpoint and
    // no output; once the image is mended, the rerun skips the finished
    // frames and writes the same poses and evaluation as the uninterrupted
    // run above (same settings, another output path).
    let frame3 = dir.path().join("flight/images/frame_000003.png");
    let good = std::fs::read(&frame3).unwrap();
    std::fs::write(&frame3, b"\x89PNG broken").unwrap();
    let poses2 = p("poses2.txt");
    let localize2 = || {
        skyloc(&[
            "localize",
            &flight,
            "--map",
            &ds,
            "--dsm-from",
            &flight,
            "-o",
            &poses2,
        ])
    };
    let r = localize2();
    assert_eq!(r.status.code(), Some(2));
    let checkpoint = dir.path().join("poses2.txt.partial.jsonl");
    assert_eq!(
        std::fs::read_to_string(&checkpoint)
            .unwrap()
            .lines()
            .count(),
        4,
        "header + frames 0-2"
    );
    assert!(!Path::new(&poses2).exists());
    // A finished frame whose image changed is localised again (frame 0
    // gets frame 1's picture: 2 of the 3 frames are reused).
    let frame0 = dir.path().join("flight/images/frame_000000.png");
    let good0 = std::fs::read(&frame0).unwrap();
    std::fs::copy(dir.path().join("flight/images/frame_000001.png"), &frame0).unwrap();
    let r = localize2();
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(err.contains("resuming: 2 of 8"), "{err}");
    // Mended: frame 0 again from its own picture, frames 1-2 reused, the
    // rest localised.
    std::fs::write(&frame0, good0).unwrap();
    std::fs::write(&frame3, good).unwrap();
    let r = localize2();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(
        String::from_utf8_lossy(&r.stderr).contains("resuming: 2 of 8"),
        "{}",
        String::from_utf8_lossy(&r.stderr)
    );
    assert!(!checkpoint.exists());
    assert_eq!(
        std::fs::read(&poses2).unwrap(),
        std::fs::read(&poses).unwrap()
    );
    let eval = |f: &str| -> serde_json::Value {
        serde_json::from_str::<serde_json::Value>(&std::fs::read_to_string(f).unwrap()).unwrap()
            ["evaluation"]
            .clone()
    };
    assert_eq!(eval(&p("poses2.json")), eval(&p("poses.json")));
    let night = dir.path().join("flight").join("variants").join("night");
    let enh = p("enh");
    skyloc_ok(&["enhance", night.to_str().unwrap(), "-o", &enh]);
    let loc = p("poses.json");
    let report = |out: &str| {
        skyloc_ok(&[
            "report",
            "-o",
            out,
            "--flight",
            &flight,
            "--map",
            &ds,
            "--localize",
            &loc,
            "--enhanced",
            &enh,
            "--examples",
            "2",
        ]);
    };
    let (a, b) = (p("a"), p("b"));
    report(&a);
    let a = Path::new(&a);
    let js: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("report.json")).unwrap()).unwrap();
    let frames = js["inputs"]["frames"].as_u64().unwrap();
    assert!(frames > 0);
    assert_eq!(js["localisation"][0]["frames"].as_u64(), Some(frames));
    assert!(js["localisation"][0]["rmse_m"].is_number());
    assert!(js["icp"][0]["icp_ran"].as_u64().unwrap() > 0);
    // The shipped enhancer brings night frames closer to the day frames.
    let psnr = &js["enhancement"]["psnr_db_vs_day"];
    assert!(
        psnr["enhanced"].as_f64().unwrap() > psnr["night"].as_f64().unwrap(),
        "{psnr}"
    );
    // Every evaluated split also has its night rows, raw and enhanced.
    if let Some(r) = js["retrieval"].as_object() {
        let night = r.keys().filter(|k| k.contains("night queries")).count();
        assert_eq!(night, r.len() / 2, "{:?}", r.keys().collect::<Vec<_>>());
    }
    for f in [
        "error_cdf.svg",
        "track_0.svg",
        "map.png",
        "icp_before_after.svg",
        "enhancement.png",
    ] {
        assert!(a.join("figures").join(f).is_file(), "missing {f}");
    }
    let html = std::fs::read_to_string(a.join("report.html")).unwrap();
    assert!(html.contains("<img src=\"figures/track_0.svg\""));
    let md = std::fs::read_to_string(a.join("report.md")).unwrap();
    assert!(md.contains("LumiLoc table 2 layout"), "{md}");
    // The track plot embeds the map picture (an SVG shown through <img>
    // loads no external file: a reference by path would draw nothing).
    let track = std::fs::read_to_string(a.join("figures").join("track_0.svg")).unwrap();
    assert!(track.contains("href=\"data:image/jpeg;base64,/9j/"));
    assert!(!track.contains("href=\"map.png\""));
    // Same inputs, same bytes.
    report(&b);
    let b = Path::new(&b);
    for f in ["report.md", "report.html", "report.json"] {
        // No output path is printed into the report.
        assert_eq!(
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
            "{f}"
        );
    }
    for f in ["error_cdf.svg", "map.png", "enhancement.png"] {
        assert_eq!(
            std::fs::read(a.join("figures").join(f)).unwrap(),
            std::fs::read(b.join("figures").join(f)).unwrap(),
            "{f}"
        );
    }
    // A missing localisation report is named.
    let r = skyloc(&[
        "report",
        "-o",
        &p("c"),
        "--flight",
        &flight,
        "--map",
        &ds,
        "--no-retrieval",
        "--localize",
        &p("missing.json"),
    ]);
    assert_eq!(r.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&r.stderr).contains("missing.json"));
}

#[test]
fn dataset_build_scheme_flags() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_string_lossy().into_owned();
    let (flight, ds) = (p("flight"), p("ds"));
    skyloc_ok(&[
        "sim",
        "flight",
        "-o",
        &flight,
        "--frames",
        "2",
        "--size-px",
        "64",
        "48",
    ]);
    let fails = |args: &[&str], needle: &str| {
        let mut all = vec!["dataset", "build", &flight, "-o", &ds, "--quiet"];
        all.extend_from_slice(args);
        let out = skyloc(&all);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    };
    fails(
        &["--scheme", "visloc", "--zooms", "3"],
        "--zooms does not apply",
    );
    fails(&["--area", "03"], "--area needs --scheme visloc");
    fails(&["--scheme", "web-mercator"], "needs --zooms");
    // Nothing was written by the refused commands.
    assert!(!Path::new(&ds).exists());
}

/// `CAMERA.json` of the downscaled Brighton photos (ODM's calibration).
const BRIGHTON_CAMERA: &str = r#"{"width": 1000, "height": 562, "fx": 561.6906, "fy": 561.6906, "cx": 500, "cy": 281, "k1": 0.006, "k2": 0.016}"#;

#[test]
fn locate_a_real_photo_without_gnss_and_fail_cleanly_on_a_blank_one() {
    let Some(b) = shared("brighton") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let cam = dir.path().join("camera.json");
    std::fs::write(&cam, BRIGHTON_CAMERA).unwrap();
    let pose = dir.path().join("out/pose.json");
    let png = dir.path().join("matches.png");
    let ortho = b.join("odm/odm_orthophoto.tif");
    let dsm = b.join("odm/dsm.tif");
    let photo = b.join("images/DJI_0033.JPG");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let out = skyloc(&[
        "locate",
        &s(&photo),
        "--ortho",
        &s(&ortho),
        "--dsm",
        &s(&dsm),
        "--camera",
        &s(&cam),
        "-o",
        &s(&pose),
        "--matches-png",
        &s(&png),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&pose).unwrap()).unwrap();
    assert_eq!(v["status"], "localised");
    assert!(v["inliers"].as_u64().unwrap() >= 12);
    let q: Vec<f64> = v["q"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert!((q.iter().map(|x| x * x).sum::<f64>() - 1.0).abs() < 1e-9);
    // ODM's camera centre of this photo, from shots.geojson.
    let (flight, _) = skyloc_dataset::inputs::odm::OdmSurvey::open(
        &b,
        &skyloc_dataset::inputs::odm::OdmParams::default(),
    )
    .unwrap();
    let gt = flight
        .frames
        .iter()
        .find(|f| f.name == "DJI_0033")
        .unwrap()
        .pose()
        .unwrap()
        .camera_center();
    let c: Vec<f64> = v["centre"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let d = ((c[0] - gt[0]).powi(2) + (c[1] - gt[1]).powi(2) + (c[2] - gt[2]).powi(2)).sqrt();
    assert!(d < 3.0, "{d} m from ODM's centre");
    assert!(std::fs::metadata(&png).unwrap().len() > 1000);
    // The homography solver (four points on the fitted ground plane) finds
    // the same photo.
    let hpose = dir.path().join("out/pose-h.json");
    let out = skyloc(&[
        "locate",
        &s(&photo),
        "--ortho",
        &s(&ortho),
        "--dsm",
        &s(&dsm),
        "--camera",
        &s(&cam),
        "-o",
        &s(&hpose),
        "--solver",
        "homography",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let h: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&hpose).unwrap()).unwrap();
    assert_eq!(h["status"], "localised");
    let hc: Vec<f64> = h["centre"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let dh = ((hc[0] - gt[0]).powi(2) + (hc[1] - gt[1]).powi(2) + (hc[2] - gt[2]).powi(2)).sqrt();
    assert!(dh < 3.0, "{dh} m from ODM's centre (homography)");

    // A blank frame: exit 0, status failed with a reason.
    let blank = dir.path().join("blank.png");
    image::GrayImage::from_pixel(1000, 562, image::Luma([128]))
        .save(&blank)
        .unwrap();
    let out = skyloc(&[
        "locate",
        &s(&blank),
        "--ortho",
        &s(&ortho),
        "--dsm",
        &s(&dsm),
        "--camera",
        &s(&cam),
        "-o",
        &s(&pose),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&pose).unwrap()).unwrap();
    assert_eq!(v["status"], "failed");
    assert!(
        v["reason"].as_str().unwrap().contains("too few matches"),
        "{v}"
    );
    assert!(v["q"].is_null() && v["centre"].is_null());
}

#[test]
fn locate_bad_input_exits_2_naming_the_file_and_writes_nothing() {
    let Some(b) = shared("brighton") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let cam = dir.path().join("camera.json");
    std::fs::write(&cam, BRIGHTON_CAMERA).unwrap();
    let ortho = b.join("odm/odm_orthophoto.tif");
    let dsm = b.join("odm/dsm.tif");
    let photo = b.join("images/DJI_0033.JPG");
    let pose = dir.path().join("pose.json");
    // Not an image.
    let not_image = dir.path().join("frame.png");
    std::fs::write(&not_image, b"hello").unwrap();
    // A map picture with no georeference.
    let plain_map = dir.path().join("plain_map.png");
    image::GrayImage::from_pixel(64, 64, image::Luma([10]))
        .save(&plain_map)
        .unwrap();
    // A DSM in another CRS than the map (UTM 16N against 15N).
    let mut other = skyloc_io::raster::read_f32(&dsm).unwrap();
    other.crs = Some(skyloc_core::crs::Crs::from_epsg(32616));
    let other_dsm = dir.path().join("dsm_16n.tif");
    skyloc_io::raster::geotiff::write_f32(&other_dsm, &other, &Default::default()).unwrap();
    // Intrinsics for another image size; a camera file that is not JSON.
    let wrong_cam = dir.path().join("wrong_camera.json");
    std::fs::write(&wrong_cam, BRIGHTON_CAMERA.replace("1000", "800")).unwrap();
    let bad_cam = dir.path().join("bad_camera.json");
    std::fs::write(&bad_cam, "{\"width\": 10").unwrap();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec![
                s(&not_image),
                "--dsm".into(),
                s(&dsm),
                "--ortho".into(),
                s(&ortho),
                "--camera".into(),
                s(&cam),
            ],
            "frame.png",
        ),
        (
            vec![
                s(&photo),
                "--dsm".into(),
                s(&dsm),
                "--ortho".into(),
                s(&plain_map),
                "--camera".into(),
                s(&cam),
            ],
            "plain_map.png",
        ),
        (
            vec![
                s(&photo),
                "--dsm".into(),
                s(&other_dsm),
                "--ortho".into(),
                s(&ortho),
                "--camera".into(),
                s(&cam),
            ],
            "dsm_16n.tif",
        ),
        (
            vec![
                s(&photo),
                "--dsm".into(),
                s(&dsm),
                "--ortho".into(),
                s(&ortho),
                "--camera".into(),
                s(&wrong_cam),
            ],
            "wrong_camera.json",
        ),
        (
            vec![
                s(&photo),
                "--dsm".into(),
                s(&dsm),
                "--ortho".into(),
                s(&ortho),
                "--camera".into(),
                s(&bad_cam),
            ],
            "bad_camera.json",
        ),
        (
            vec![
                s(&photo),
                "--ortho".into(),
                s(&ortho),
                "--camera".into(),
                s(&cam),
            ],
            "--dsm",
        ),
    ];
    for (args, name) in cases {
        let mut all = vec!["locate".to_string()];
        all.extend(args);
        all.extend(["-o".to_string(), s(&pose)]);
        let refs: Vec<&str> = all.iter().map(String::as_str).collect();
        let out = skyloc(&refs);
        let err = String::from_utf8(out.stderr).unwrap();
        assert_eq!(out.status.code(), Some(2), "{name}: {err}");
        assert!(err.contains(name), "{name}: {err}");
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(!err.contains("panicked"), "{err}");
        assert!(!pose.exists(), "{name}: wrote {}", pose.display());
    }
}

#[test]
fn locate_with_a_keypoint_network_from_an_onnx_file() {
    use skyloc_core::camera::Intrinsics;
    use skyloc_core::pose::{EulerConvention, Pose};
    use skyloc_core::raster::GeoTransform;
    let dir = tempfile::tempdir().unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let model = dir.path().join("kp.onnx");
    skyloc_ok(&["generate", "keypoint-model", "-o", &s(&model)]);
    // A 1 m/px map in a local frame, a north-up frame at its scale.
    let mut ortho = skyloc_match::testing::texture(480, 480, 5);
    ortho.geo = Some(GeoTransform::north_up(1000.0, 2000.0, 1.0, 1.0));
    let map = dir.path().join("map.tif");
    skyloc_io::raster::geotiff::write_u8(&map, &ortho, &Default::default()).unwrap();
    let k = Intrinsics::new(320, 240, 200.0, 200.0, 160.0, 120.0).unwrap();
    let angles = EulerConvention::YawPitchRoll {
        yaw: 0.0,
        pitch: -88.0,
        roll: 1.0,
    };
    let truth = Pose::from_euler(&angles, [1230.0, 1770.0, 200.0]).unwrap();
    let frame = skyloc_match::testing::render_flat(&ortho, &truth, &k, 0.0).unwrap();
    let png = dir.path().join("frame.png");
    image::GrayImage::from_raw(320, 240, frame.data)
        .unwrap()
        .save(&png)
        .unwrap();
    let cam = dir.path().join("camera.json");
    std::fs::write(
        &cam,
        r#"{"width": 320, "height": 240, "fx": 200, "fy": 200, "cx": 160, "cy": 120}"#,
    )
    .unwrap();
    let out = dir.path().join("pose.json");
    let args = |m: &Path| {
        vec![
            "locate".to_string(),
            s(&png),
            "--ortho".into(),
            s(&map),
            "--ground-height".into(),
            "0".into(),
            "--camera".into(),
            s(&cam),
            "-o".into(),
            s(&out),
            "--keypoint-model".into(),
            s(m),
        ]
    };
    let a = args(&model);
    skyloc_ok(&a.iter().map(String::as_str).collect::<Vec<_>>());
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(v["status"], "localised", "{v}");
    let c: Vec<f64> = v["centre"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let t = truth.camera_center();
    let e = ((c[0] - t[0]).powi(2) + (c[1] - t[1]).powi(2) + (c[2] - t[2]).powi(2)).sqrt();
    assert!(e < 1.0, "{e} m");
    // A file that is not a keypoint model: exit 2, named, nothing written.
    std::fs::remove_file(&out).unwrap();
    let bad = dir.path().join("bad.onnx");
    std::fs::write(&bad, b"not onnx").unwrap();
    let a = args(&bad);
    let r = skyloc(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(r.status.code(), Some(2));
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(
        err.contains("bad.onnx") && !err.contains("panicked"),
        "{err}"
    );
    assert!(!out.exists());
}

/// Runs `skyloc` with RUST_BACKTRACE=1, killed after `limit` (a hang fails).
fn skyloc_within(args: &[&str], limit: std::time::Duration) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_skyloc"))
        .args(args)
        .env("RUST_BACKTRACE", "1")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > limit {
            let _ = child.kill();
            panic!("skyloc {args:?} still running after {limit:?}");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

/// Exit 2, one line on stderr naming `name`, no panic text, no doubled
/// OS message.
fn assert_clean_bad_input(r: &Output, name: &str) {
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(r.status.code(), Some(2), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.contains(name), "{err}");
    assert!(
        !err.contains("panicked") && !err.contains("backtrace"),
        "{err}"
    );
    if let Some(i) = err.find("(os error") {
        assert!(!err[i + 1..].contains("(os error"), "doubled: {err}");
    }
}

#[cfg(unix)]
#[test]
fn hostile_inputs_get_one_clean_line_and_never_hang_or_panic() {
    use std::time::Duration;
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let s = |q: &Path| q.to_str().unwrap().to_owned();
    let limit = Duration::from_secs(60);
    // Special files: a device behind a link, a FIFO, a link loop, a folder.
    std::os::unix::fs::symlink("/dev/zero", p("z.ply")).unwrap();
    std::os::unix::fs::symlink("/dev/urandom", p("u.xyz")).unwrap();
    let fifo = Command::new("mkfifo")
        .arg(p("f.ply"))
        .status()
        .is_ok_and(|st| st.success());
    std::os::unix::fs::symlink(p("b.pcd"), p("a.pcd")).unwrap();
    std::os::unix::fs::symlink(p("a.pcd"), p("b.pcd")).unwrap();
    std::fs::create_dir(p("d.las")).unwrap();
    let mut cases = vec!["z.ply", "u.xyz", "a.pcd", "d.las", "missing.ply"];
    if fifo {
        cases.push("f.ply");
    }
    for name in cases {
        let r = skyloc_within(&["info", &s(&p(name))], limit);
        assert_clean_bad_input(&r, name);
    }
    let r = skyloc_within(&["info", &s(&p("a.pcd"))], limit);
    assert!(String::from_utf8_lossy(&r.stderr).contains("loop"));
    // A FIFO as a model file: refused, not waited on.
    if fifo {
        std::fs::write(p("frame.png"), b"not read").unwrap();
        let r = skyloc_within(
            &[
                "embed",
                &s(&p("frame.png")),
                "--model",
                &s(&p("f.ply")),
                "-o",
                &s(&p("e.npy")),
            ],
            limit,
        );
        assert_clean_bad_input(&r, "f.ply");
    }
    // An empty list, a lone .pts count: refused, and convert writes nothing.
    std::fs::write(p("empty.xyz"), b"").unwrap();
    std::fs::write(p("count.pts"), b"12\n").unwrap();
    for name in ["empty.xyz", "count.pts"] {
        let out = p("out.ply");
        let r = skyloc_within(&["convert", &s(&p(name)), &s(&out)], limit);
        assert_clean_bad_input(&r, name);
        assert!(!out.exists());
    }
    // Corrupt LAZ point data: the decoder's panic is caught quietly.
    if let Some(laz) = shared("laspy/append-bug.laz") {
        let src = std::fs::read(laz).unwrap();
        let mut rng = skyloc_core::rng::SplitMix64::new(3);
        let mut caught = 0;
        for k in 0..12 {
            let mut b = src.clone();
            let at = 18_000 + 900 * k;
            for v in &mut b[at..at + 64] {
                *v = (rng.next_u64() & 0xFF) as u8;
            }
            let f = p(&format!("m{k}.laz"));
            std::fs::write(&f, &b).unwrap();
            let r = skyloc_within(&["info", &s(&f)], limit);
            if r.status.success() {
                continue;
            }
            assert_clean_bad_input(&r, &format!("m{k}.laz"));
            caught += usize::from(String::from_utf8_lossy(&r.stderr).contains("decoder failed"));
        }
        assert!(caught > 0, "no mutant reached the decoder's panic");
    }
    // A truncated JPEG ortho: refused by name, not rendered as grey.
    if let Some(a) = shared("autzen") {
        let jpg = std::fs::read(a.join("autzen.jpg")).unwrap();
        std::fs::write(p("t.jpg"), &jpg[..447_790]).unwrap();
        std::fs::copy(a.join("autzen.wld"), p("t.wld")).unwrap();
        let r = skyloc_within(
            &[
                "sim",
                "scene",
                "--ortho",
                &s(&p("t.jpg")),
                "--crs-wkt",
                &s(&a.join("autzen-srs.wkt")),
                "--cloud",
                &s(&a.join("autzen_trim.laz")),
                "--cloud-cell",
                "4",
                "-o",
                &s(&p("scene")),
            ],
            limit,
        );
        let err = String::from_utf8_lossy(&r.stderr);
        assert_clean_bad_input(&r, "t.jpg");
        assert!(err.contains("corrupt or truncated JPEG"), "{err}");
    }
}

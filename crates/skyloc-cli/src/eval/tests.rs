//! Unit tests of `skyloc eval`: the commands are parsed with clap and run
//! through [`super::build`] on tiny hand-made inputs.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use super::*;
use clap::Parser;
use std::path::Path;

#[derive(Debug, Parser)]
struct T {
    #[command(subcommand)]
    cmd: EvalCommand,
}

fn parse(args: &[&str]) -> EvalCommand {
    let mut v = vec!["eval"];
    v.extend_from_slice(args);
    T::try_parse_from(v).unwrap().cmd
}

/// Runs a command and checks its JSON against the command's published
/// schema (an independent validator: the `jsonschema` crate).
fn run_ok(args: &[&str]) -> Report {
    let r = build(&parse(args)).unwrap();
    let command = r.json["command"].as_str().unwrap().to_string();
    let schema = report_schema(&command).unwrap();
    let validator = jsonschema::validator_for(&schema).unwrap();
    let errors: Vec<String> = validator
        .iter_errors(&r.json)
        .map(|e| format!("{}: {e}", e.instance_path))
        .collect();
    assert!(
        errors.is_empty(),
        "{command} report vs its schema: {errors:#?}"
    );
    r
}

/// The schemas in docs/schemas are the ones the code generates; run with
/// `SKYLOC_BLESS=1` to rewrite them after a report type changed.
#[test]
fn published_schemas_are_current() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/schemas");
    for command in SCHEMA_COMMANDS {
        let schema = report_schema(command).unwrap();
        // A schema that is itself valid draft 2020-12.
        jsonschema::meta::validate(&schema).unwrap();
        let text = serde_json::to_string_pretty(&schema).unwrap() + "\n";
        let path = dir.join(format!("eval-{command}.schema.json"));
        if std::env::var_os("SKYLOC_BLESS").is_some() {
            std::fs::write(&path, &text).unwrap();
        }
        let published = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            published == text,
            "{} is stale: rerun this test with SKYLOC_BLESS=1",
            path.display()
        );
    }
    assert!(report_schema("nope").is_none());
    // A report that breaks the schema is caught.
    let schema = report_schema("image").unwrap();
    let validator = jsonschema::validator_for(&schema).unwrap();
    assert!(!validator.is_valid(&serde_json::json!({"command": "image"})));
}

/// The whole error chain, as `main` prints it.
fn run_err(args: &[&str]) -> String {
    let e = build(&parse(args)).unwrap_err();
    e.chain()
        .map(ToString::to_string)
        .collect::<Vec<_>>()
        .join(": ")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn npy(path: &Path, rows: usize, cols: usize, data: &[f32]) {
    skyloc_metrics::retrieval::io::write_npy_f32(path, rows, cols, data).unwrap();
}

/// Gallery: 4 zoom-7 tiles with 2-D descriptors; queries qa, qb, qc.
/// qa = tile 0 (positive 0): rank 1. qb = (0, 1) with positive 0: scores
/// 0, 1, 0.8, 0 -> order 1, 2, 0, 3: rank 3. qc = tile 2 (positive 2): rank 1.
/// So R@1 = 2/3, R@5 = 1, AP = (1 + 1/3 + 1) / 3.
fn tiny_retrieval(dir: &Path) {
    let p = |n: &str| dir.join(n);
    std::fs::write(
        p("g.txt"),
        "7_0_0_0.png\n7_0_1_0.png\n7_0_0_1.png\n7_0_1_1.png\n",
    )
    .unwrap();
    npy(
        &p("g.npy"),
        4,
        2,
        &[1.0, 0.0, 0.0, 1.0, 0.6, 0.8, -1.0, 0.0],
    );
    std::fs::write(p("q.txt"), "qa\nqb\nqc\n").unwrap();
    npy(&p("q.npy"), 3, 2, &[1.0, 0.0, 0.0, 1.0, 0.6, 0.8]);
    let json = r#"[
      {"drone_img_name":"qa","drone_loc_x_y":[43.2,43.2],"pair_pos_sate_img_list":["7_0_0_0.png"],"drone_metadata":{"height":120}},
      {"drone_img_name":"qb","drone_loc_x_y":[43.2,43.2],"pair_pos_sate_img_list":["7_0_0_0.png"],"drone_metadata":{"height":250}},
      {"drone_img_name":"qc","drone_loc_x_y":[43.2,129.6],"pair_pos_sate_img_list":["7_0_0_1.png"],"drone_metadata":{"height":250}},
      {"drone_img_name":"qx","pair_pos_sate_img_list":[]}
    ]"#;
    std::fs::write(p("t.json"), json).unwrap();
}

fn retrieval_args(dir: &Path) -> Vec<String> {
    let p = |n: &str| dir.join(n).to_string_lossy().into_owned();
    vec![
        "retrieval".into(),
        "--pairs".into(),
        p("t.json"),
        "--query".into(),
        p("q.npy"),
        "--query-names".into(),
        p("q.txt"),
        "--gallery".into(),
        p("g.npy"),
        "--gallery-names".into(),
        p("g.txt"),
    ]
}

fn refs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

#[test]
fn retrieval_known_recall_and_report_files() {
    let dir = tempfile::tempdir().unwrap();
    tiny_retrieval(dir.path());
    let mut a = retrieval_args(dir.path());
    a.extend(["--altitude-edges".into(), "200".into()]);
    let r = run_ok(&refs(&a));
    let all = &r.json["all"];
    assert_eq!(all["queries"], 3);
    assert_eq!(r.json["skipped_without_positive"], 1);
    let r1 = all["recall"][0]["value"].as_f64().unwrap();
    assert_eq!(all["recall"][0]["k"], 1);
    assert!((r1 - 200.0 / 3.0).abs() < 1e-9, "{r1}");
    let r5 = all["recall"][4]["value"].as_f64().unwrap();
    assert_eq!(r5, 100.0);
    let ap = all["ap_sklearn"].as_f64().unwrap();
    assert!(
        (ap - 100.0 * (1.0 + 1.0 / 3.0 + 1.0) / 3.0).abs() < 1e-9,
        "{ap}"
    );
    // Dis@1: qa top-1 tile 0 (0 m), qb top-1 tile 1 (86.4 m), qc tile 2 (0 m).
    let dis1 = all["spatial"]["dis"][0]["value"].as_f64().unwrap();
    assert!((dis1 - 86.4 / 3.0).abs() < 1e-9, "{dis1}");
    assert_eq!(r.json["command"], "retrieval");
    assert!(
        r.markdown.contains("| all | 66.67 | 100.00 |"),
        "{}",
        r.markdown
    );
    assert!(r.markdown.contains("height <200"), "{}", r.markdown);
    assert!(r.markdown.contains("Ties:"), "{}", r.markdown);
    // The same from a score matrix and from ranked lists.
    let p = |n: &str| dir.path().join(n);
    npy(
        &p("s.npy"),
        3,
        4,
        &[1.0, 0.0, 0.6, -1.0, 0.0, 1.0, 0.8, 0.0, 0.6, 0.8, 1.0, -0.6],
    );
    let sr = run_ok(&[
        "retrieval",
        "--pairs",
        s(&p("t.json")),
        "--scores",
        s(&p("s.npy")),
        "--query-names",
        s(&p("q.txt")),
        "--gallery-names",
        s(&p("g.txt")),
    ]);
    assert_eq!(sr.json["all"], r.json["all"]);
    std::fs::write(
        p("r.txt"),
        "qa 7_0_0_0.png 7_0_0_1.png 7_0_1_0.png 7_0_1_1.png\nqb 7_0_1_0.png 7_0_0_1.png 7_0_0_0.png 7_0_1_1.png\nqc 7_0_0_1.png 7_0_1_0.png 7_0_0_0.png 7_0_1_1.png\n",
    )
    .unwrap();
    let rr = run_ok(&[
        "retrieval",
        "--pairs",
        s(&p("t.json")),
        "--ranked",
        s(&p("r.txt")),
        "--gallery-names",
        s(&p("g.txt")),
    ]);
    assert_eq!(rr.json["all"]["recall"], r.json["all"]["recall"]);
    // --out writes the report files.
    let out = dir.path().join("out");
    write_report(&out, &r).unwrap();
    for f in [
        "report.md",
        "report.json",
        "recall_at_k.svg",
        "accuracy_vs_distance.svg",
        "recall_at_k.png",
        "accuracy_vs_distance.png",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let png = image::open(out.join("recall_at_k.png")).unwrap().to_rgb8();
    assert_eq!(png.dimensions(), (1280, 840));
    let back: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(back, r.json);
}

#[test]
fn retrieval_bad_inputs_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    tiny_retrieval(dir.path());
    let a = retrieval_args(dir.path());
    let p = |n: &str| dir.path().join(n);
    // Name count != descriptor count.
    std::fs::write(p("q.txt"), "qa\nqb\n").unwrap();
    let e = run_err(&refs(&a));
    assert!(
        e.contains("q.npy") && e.contains("3 descriptors but 2 names"),
        "{e}"
    );
    // Duplicate name.
    std::fs::write(p("q.txt"), "qa\nqb\nqa\n").unwrap();
    let e = run_err(&refs(&a));
    assert!(e.contains("q.txt:3") && e.contains("duplicate"), "{e}");
    // NaN descriptor.
    std::fs::write(p("q.txt"), "qa\nqb\nqc\n").unwrap();
    npy(&p("q.npy"), 3, 2, &[1.0, 0.0, f32::NAN, 1.0, 0.6, 0.8]);
    let e = run_err(&refs(&a));
    assert!(
        e.to_lowercase().contains("finite") || e.contains("NaN"),
        "{e}"
    );
    // Unknown query name in the JSON.
    npy(&p("q.npy"), 3, 2, &[1.0, 0.0, 0.0, 1.0, 0.6, 0.8]);
    std::fs::write(p("q.txt"), "qa\nqb\nqz\n").unwrap();
    let e = run_err(&refs(&a));
    assert!(e.contains("t.json") && e.contains("qc"), "{e}");
    // Empty query set.
    std::fs::write(
        p("t.json"),
        r#"[{"drone_img_name":"qa","pair_pos_sate_img_list":[]}]"#,
    )
    .unwrap();
    let e = run_err(&refs(&a));
    assert!(e.contains("empty query set"), "{e}");
    // Two ranking sources.
    let mut b = a.clone();
    b.extend(["--ranked".into(), "x.txt".into()]);
    let v: Vec<&str> = std::iter::once("eval").chain(refs(&b)).collect();
    assert!(T::try_parse_from(v).is_err());
}

const GT: &str = "# gt\na 1 0 0 0 0 0 0\nb 1 0 0 0 1 0 0\nc 1 0 0 0 0 0 0\nd 1 0 0 0 0 0 5\n";

#[test]
fn pose_recall_conditions_and_formats() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    std::fs::write(p("gt.txt"), GT).unwrap();
    // a exact; b exactly 0.5 m off (t differs by 0.5 -> centre differs by
    // 0.5); c rotated 3 degrees about z; d missing.
    let (h, q) = (1.5f64.to_radians().cos(), 1.5f64.to_radians().sin());
    std::fs::write(
        p("est.txt"),
        format!("a 1 0 0 0 0 0 0\nb 1 0 0 0 1.5 0 0\nc {h} 0 0 {q} 0 0 0\n"),
    )
    .unwrap();
    std::fs::write(p("cond.txt"), "a day\nb day\nc night\nd night\n").unwrap();
    let r = run_ok(&[
        "pose",
        "--gt",
        s(&p("gt.txt")),
        "--est",
        s(&p("est.txt")),
        "--conditions",
        s(&p("cond.txt")),
    ]);
    // aachen_v1_1, strict: (0.25, 2): a -> 25 %; (0.5, 5): a, c (b is at
    // the bound) -> 50 %; (5, 10): a, b, c -> 75 %.
    let rec: Vec<f64> = r.json["all"]["recall"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["percent"].as_f64().unwrap())
        .collect();
    assert_eq!(rec, vec![25.0, 50.0, 75.0]);
    let night = &r.json["conditions"]["night"]["recall"];
    assert_eq!(night[0]["percent"], 0.0);
    assert_eq!(night[1]["percent"], 50.0);
    assert_eq!(r.json["all"]["localized"], 3);
    assert!(
        r.markdown.contains("| all | 25.0 / 50.0 / 75.0 |"),
        "{}",
        r.markdown
    );
    assert_eq!(r.plots.len(), 2);
    // Custom bins, inclusive: b at exactly 0.5 m counts at (0.5, 5).
    let r = run_ok(&[
        "pose",
        "--gt",
        s(&p("gt.txt")),
        "--est",
        s(&p("est.txt")),
        "--thresholds",
        "0.5,5",
        "--comparison",
        "inclusive",
    ]);
    let v = r.json["all"]["recall"][0]["percent"].as_f64().unwrap();
    assert_eq!(v, 75.0);
    assert!(r.markdown.contains("<= bound"), "{}", r.markdown);
    // The same estimate as COLMAP images.txt and kapture trajectories.
    std::fs::write(
        p("images.txt"),
        format!(
            "# COLMAP\n1 1 0 0 0 0 0 0 1 a\n\n2 1 0 0 0 1.5 0 0 1 b\n1 2 -1\n3 {h} 0 0 {q} 0 0 0 1 c\n\n"
        ),
    )
    .unwrap();
    let rc = run_ok(&[
        "pose",
        "--gt",
        s(&p("gt.txt")),
        "--est",
        s(&p("images.txt")),
        "--est-format",
        "colmap",
    ]);
    assert_eq!(
        rc.json["all"]["recall"],
        run_ok(&["pose", "--gt", s(&p("gt.txt")), "--est", s(&p("est.txt"))]).json["all"]["recall"]
    );
    std::fs::write(
        p("trajectories.txt"),
        format!("# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz\n0, cam, 1, 0, 0, 0, 0, 0, 0\n1, cam, 1, 0, 0, 0, 1.5, 0, 0\n2, cam, {h}, 0, 0, {q}, 0, 0, 0\n"),
    )
    .unwrap();
    std::fs::write(p("records_camera.txt"), "0, cam, a\n1, cam, b\n2, cam, c\n").unwrap();
    let rk = run_ok(&[
        "pose",
        "--gt",
        s(&p("gt.txt")),
        "--est",
        s(&p("trajectories.txt")),
        "--est-format",
        "kapture",
        "--est-records",
        s(&p("records_camera.txt")),
    ]);
    assert_eq!(rk.json["all"], rc.json["all"]);
}

#[test]
fn pose_malformed_line_names_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    std::fs::write(p("gt.txt"), GT).unwrap();
    std::fs::write(p("est.txt"), "a 1 0 0 0 0 0 0\nb 1 0 0 0 1 0\n").unwrap();
    let e = run_err(&["pose", "--gt", s(&p("gt.txt")), "--est", s(&p("est.txt"))]);
    assert!(e.contains("est.txt:2:") && e.contains("fields"), "{e}");
    std::fs::write(p("est.txt"), "a 1 0 0 0 0 0 0\n\nb 0.5 0 0 0 1 0 0\n").unwrap();
    let e = run_err(&["pose", "--gt", s(&p("gt.txt")), "--est", s(&p("est.txt"))]);
    assert!(e.contains("est.txt:3:") && e.contains("norm"), "{e}");
    std::fs::write(p("est.txt"), "zz 1 0 0 0 0 0 0\n").unwrap();
    let e = run_err(&["pose", "--gt", s(&p("gt.txt")), "--est", s(&p("est.txt"))]);
    assert!(
        e.contains("est.txt:1:") && e.contains("not in the ground truth"),
        "{e}"
    );
    std::fs::write(p("gt.txt"), "# nothing\n").unwrap();
    std::fs::write(p("est.txt"), "").unwrap();
    let e = run_err(&["pose", "--gt", s(&p("gt.txt")), "--est", s(&p("est.txt"))]);
    assert!(e.contains("gt.txt") && e.contains("empty query set"), "{e}");
    let e = run_err(&[
        "pose",
        "--gt",
        s(&p("gt.txt")),
        "--est",
        s(&p("est.txt")),
        "--preset",
        "nope",
    ]);
    assert!(e.contains("unknown preset"), "{e}");
}

#[test]
fn rig_sim_current_vs_modified() {
    let r = run_ok(&["rig-sim", "--points", "400"]);
    let rows = r.json["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 6);
    let pct = |i: usize, k: usize| rows[i]["percent"][k].as_f64().unwrap();
    for route in [0, 3] {
        assert_eq!(rows[route]["method"], "current");
        assert_eq!(rows[route + 1]["method"], "rig");
        for k in 0..3 {
            assert!(pct(route + 1, k) > pct(route, k), "{rows:?}");
        }
    }
    assert!(
        r.markdown.contains("| straight | current |"),
        "{}",
        r.markdown
    );
    assert!(r.markdown.contains("20.5 / 62.5 / 70.0"));
    let e = run_err(&["rig-sim", "--success", "1.5"]);
    assert!(e.contains("success"), "{e}");
}

#[test]
fn rank_csv_and_json_agree() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    std::fs::write(
        p("lb.csv"),
        "method,condition,a,b\nM1,day,90,95\nM1,night,50,60\nM2,day,80,85\nM2,night,60,70\nM3,day,80,85\nM3,night,60,70\n",
    )
    .unwrap();
    std::fs::write(
        p("lb.json"),
        r#"{"conditions":["day","night"],"methods":[
          {"name":"M1","values":[[90,95],[50,60]]},
          {"name":"M2","values":[[80,85],[60,70]]},
          {"name":"M3","values":[[80,85],[60,70]]}]}"#,
    )
    .unwrap();
    let a = run_ok(&["rank", "--leaderboard", s(&p("lb.csv"))]);
    let b = run_ok(&["rank", "--leaderboard", s(&p("lb.json"))]);
    assert_eq!(a.json["rankings"], b.json["rankings"]);
    // M2 and M3 are identical: they share a rank in every ranking.
    for r in a.json["rankings"].as_array().unwrap() {
        let groups = r["balanced"].as_array().unwrap();
        assert!(
            groups
                .iter()
                .any(|g| g["methods"] == serde_json::json!(["M2", "M3"])),
            "{r}"
        );
    }
    assert!(
        a.markdown.contains("| M1 | 90.0 / 95.0 | 50.0 / 60.0 |"),
        "{}",
        a.markdown
    );
    std::fs::write(
        p("bad.json"),
        r#"{"conditions":["day"],"methods":[{"name":"M1","values":[]}]}"#,
    )
    .unwrap();
    let e = run_err(&["rank", "--leaderboard", s(&p("bad.json"))]);
    assert!(e.contains("bad.json") && e.contains("M1"), "{e}");
}

#[test]
fn stats_values_and_trajectory() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    std::fs::write(p("e.txt"), "# errors\n3\n4\n").unwrap();
    let r = run_ok(&["stats", "--errors", s(&p("e.txt"))]);
    let rmse = r.json["position"]["rmse"].as_f64().unwrap();
    assert!((rmse - 12.5f64.sqrt()).abs() < 1e-12);
    assert_eq!(r.json["position"]["max"], 4.0);
    std::fs::write(p("e.txt"), "3\nx\n").unwrap();
    let e = run_err(&["stats", "--errors", s(&p("e.txt"))]);
    assert!(e.contains("e.txt:2:"), "{e}");
    // Trajectory: the estimate is the ground truth shifted by (1, 0, 0):
    // raw error 1 m everywhere, ATE after SE(3) alignment 0.
    let mut gt = String::new();
    let mut est = String::new();
    for i in 0..6 {
        let (x, y, z) = (i as f64, (i * i) as f64 * 0.1, (i % 2) as f64);
        gt.push_str(&format!("f{i} 1 0 0 0 {x} {y} {z}\n"));
        est.push_str(&format!("f{i} 1 0 0 0 {} {y} {z}\n", x + 1.0));
    }
    std::fs::write(p("gt.txt"), gt).unwrap();
    std::fs::write(p("est.txt"), est).unwrap();
    let r = run_ok(&[
        "stats",
        "--gt",
        s(&p("gt.txt")),
        "--est",
        s(&p("est.txt")),
        "--gt-format",
        "center",
        "--est-format",
        "center",
    ]);
    assert!((r.json["position"]["mean"].as_f64().unwrap() - 1.0).abs() < 1e-12);
    assert!(
        r.json["ate_se3"]["position"]["rmse"].as_f64().unwrap() < 1e-9,
        "{}",
        r.json
    );
    assert!(r.json["rpe"]["translation"]["max"].as_f64().unwrap() < 1e-9);
    assert!(r.markdown.contains("ATE SE(3)"), "{}", r.markdown);
}

#[test]
fn image_psnr_known_mse() {
    use skyloc_core::raster::Raster;
    use skyloc_io::raster::geotiff;
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let (w, h) = (16usize, 16usize);
    let base: Vec<u8> = (0..w * h).map(|i| (i % 200) as u8 + 20).collect();
    let mut test = base.clone();
    test[0] += 16; // one sample off by 16: MSE = 256 / 256 = 1
    let write = |name: &str, d: &[u8]| {
        geotiff::write_u8(
            &p(name),
            &Raster::new(w, h, 1, d.to_vec()).unwrap(),
            &geotiff::WriteOptions::default(),
        )
        .unwrap();
    };
    write("ref.tif", &base);
    write("test.tif", &test);
    let r = run_ok(&[
        "image",
        "--image",
        s(&p("test.tif")),
        "--reference",
        s(&p("ref.tif")),
    ]);
    let psnr = r.json["psnr_db"].as_f64().unwrap();
    assert!(
        (psnr - 10.0 * (255.0f64 * 255.0).log10()).abs() < 1e-9,
        "{psnr}"
    );
    let ssim = r.json["ssim"]["luminance"].as_f64().unwrap();
    assert!(ssim > 0.9 && ssim < 1.0, "{ssim}");
    assert!(r.json["snr_db"].as_f64().unwrap().is_finite());
    let only = run_ok(&["image", "--image", s(&p("ref.tif"))]);
    assert!(only.json["psnr_db"].is_null());
}

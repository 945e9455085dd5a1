//! Tests of the inference backends: every op against the naive reference
//! interpreter, ONNX Runtime against tract, and bad inputs.

use super::*;
use crate::contract::{CONTRACT_VERSION, Normalisation, TensorSpec};
use crate::graph::{Graph, GraphBuilder};
use crate::onnx::to_onnx_bytes;
use crate::rng::SplitMix64;

/// Largest accepted difference to the reference.
const TOL: f32 = 1e-4;

fn spec(name: &str, channels: usize, multiple_of: usize) -> TensorSpec {
    let dynamic = |n: &str, m: usize| Dim::Dynamic {
        name: n.into(),
        multiple_of: m,
    };
    TensorSpec {
        name: name.into(),
        shape: vec![
            dynamic("N", 1),
            Dim::Fixed(channels),
            dynamic("H", multiple_of),
            dynamic("W", multiple_of),
        ],
        normalisation: Some(Normalisation::unit(channels)),
        description: "test input".into(),
    }
}

fn contract(inputs: Vec<TensorSpec>) -> ModelContract {
    ModelContract {
        version: CONTRACT_VERSION,
        task: "test".into(),
        architecture: "test".into(),
        inputs,
        outputs: Vec::new(),
        extra: serde_json::Value::Null,
    }
}

/// A builder whose contract declares input `x` with `c` channels.
fn builder(name: &str, seed: u64, c: usize) -> GraphBuilder {
    GraphBuilder::new(name, seed, contract(vec![spec("x", c, 1)]))
}

fn random(shape: &[usize], seed: u64) -> Tensor {
    let mut r = SplitMix64::new(seed);
    let n = shape.iter().product();
    Tensor {
        shape: shape.to_vec(),
        data: (0..n).map(|_| r.normal() as f32).collect(),
    }
}

/// Sets every parameter named `*{suffix}` to seeded values in `[lo, hi)`.
fn randomise(g: &mut Graph, suffix: &str, lo: f64, hi: f64, seed: u64) {
    let mut r = SplitMix64::new(seed);
    for (name, t) in g.params.iter_mut() {
        if name.ends_with(suffix) {
            for v in &mut t.data {
                *v = (lo + (hi - lo) * r.uniform()) as f32;
            }
        }
    }
}

/// One test case: a graph and its inputs.
struct Case {
    graph: Graph,
    inputs: Vec<Tensor>,
}

fn single(b: GraphBuilder, shape: &[usize], seed: u64) -> Case {
    Case {
        graph: b.finish().unwrap(),
        inputs: vec![random(shape, seed)],
    }
}

fn cases() -> Vec<Case> {
    let mut out = Vec::new();

    // Conv 3x3, stride 1, bias (non-zero); then BatchNorm with random stats.
    let mut b = builder("conv_bn", 1, 3);
    let x = b.input("x", 3);
    let c = b.conv("c", &x, 5, 3, 1, 1, true);
    let n = b.batch_norm("bn", &c);
    b.output(&n);
    let mut case = single(b, &[2, 3, 6, 7], 11);
    randomise(&mut case.graph, ".bias", -0.5, 0.5, 2);
    randomise(&mut case.graph, "bn.weight", 0.5, 1.5, 3);
    randomise(&mut case.graph, "running_mean", -0.3, 0.3, 4);
    randomise(&mut case.graph, "running_var", 0.5, 2.0, 5);
    out.push(case);

    // Strided conv on an odd size, no bias; grouped conv; 1x1 conv.
    let mut b = builder("conv_stride_groups", 2, 4);
    let x = b.input("x", 4);
    let s = b.conv("s", &x, 6, 3, 2, 1, false);
    let g = b.conv("g", &s, 6, 3, 1, 2, true);
    let p = b.conv("p", &g, 3, 1, 1, 1, true);
    b.output(&p);
    let mut case = single(b, &[1, 4, 9, 7], 12);
    randomise(&mut case.graph, ".bias", -0.5, 0.5, 6);
    out.push(case);

    // Depthwise 5x5 conv.
    let mut b = builder("depthwise", 3, 4);
    let x = b.input("x", 4);
    let d = b.conv("d", &x, 4, 5, 1, 4, false);
    b.output(&d);
    out.push(single(b, &[1, 4, 6, 5], 13));

    // Element-wise activations.
    let mut b = builder("activations", 4, 3);
    let x = b.input("x", 3);
    let r = b.relu("r", &x);
    let s = b.sigmoid("s", &x);
    let c = b.clip("c", &x, -0.5, 0.75);
    b.output(&r);
    b.output(&s);
    b.output(&c);
    out.push(single(b, &[1, 3, 4, 5], 14));

    // Add and Mul with broadcasting: [N,1,H,W] spatial map, [N,C,1,1] gate.
    let mut b = GraphBuilder::new(
        "broadcast",
        5,
        contract(vec![spec("x", 4, 1), spec("m", 1, 1)]),
    );
    let x = b.input("x", 4);
    let m = b.input("m", 1);
    let spatial = b.mul("spatial", &x, &m);
    let gap = b.global_avg_pool("gap", &x);
    let gate = b.sigmoid("gate", &gap);
    let channel = b.mul("channel", &spatial, &gate);
    let sum = b.add("sum", &channel, &m);
    let sum2 = b.add("sum2", &sum, &gap);
    b.output(&sum2);
    out.push(Case {
        graph: b.finish().unwrap(),
        inputs: vec![random(&[2, 4, 5, 6], 15), random(&[2, 1, 5, 6], 16)],
    });

    // Average pooling (floor on an odd size) and global average pooling.
    let mut b = builder("pools", 6, 3);
    let x = b.input("x", 3);
    let a = b.avg_pool("a", &x, 2, 2);
    let a3 = b.avg_pool("a3", &x, 3, 2);
    let g = b.global_avg_pool("g", &x);
    b.output(&a);
    b.output(&a3);
    b.output(&g);
    out.push(single(b, &[2, 3, 7, 9], 17));

    // Bilinear 2x upsampling on odd sizes.
    let mut b = builder("upsample", 7, 2);
    let x = b.input("x", 2);
    let u = b.upsample2x("u", &x);
    b.output(&u);
    out.push(single(b, &[1, 2, 5, 7], 18));

    let mut b = builder("upsample_1px", 8, 2);
    let x = b.input("x", 2);
    let u = b.upsample2x("u", &x);
    let u2 = b.upsample2x("u2", &u);
    b.output(&u2);
    out.push(single(b, &[2, 2, 1, 3], 19));

    // Flatten + Gemm + L2Normalize (a descriptor head).
    let mut b = builder("head", 9, 6);
    let x = b.input("x", 6);
    let g = b.global_avg_pool("g", &x);
    let f = b.flatten("f", &g, 6);
    let fc = b.gemm("fc", &f, 4);
    let l2 = b.l2_normalize("l2", &fc);
    b.output(&fc);
    b.output(&l2);
    let mut case = single(b, &[3, 6, 4, 4], 20);
    randomise(&mut case.graph, "fc.bias", -0.5, 0.5, 7);
    out.push(case);

    // Flatten of a spatial map into Gemm.
    let mut b = builder("flatten_spatial", 10, 2);
    let x = b.input("x", 2);
    let f = b.flatten("f", &x, 2 * 3 * 3);
    let fc = b.gemm("fc", &f, 5);
    b.output(&fc);
    out.push(single(b, &[2, 2, 3, 3], 21));

    // L2Normalize along channels of a feature map.
    let mut b = builder("l2_map", 11, 5);
    let x = b.input("x", 5);
    let l2 = b.l2_normalize("l2", &x);
    b.output(&l2);
    out.push(single(b, &[1, 5, 3, 4], 22));

    // GeM: inputs include negatives (clamped to eps), p = 3.
    let mut b = builder("gem", 12, 4);
    let x = b.input("x", 4);
    let r = b.relu("r", &x);
    let g = b.gem("g", &r, 3.0);
    let g2 = b.gem("g2", &x, 2.5);
    b.output(&g);
    b.output(&g2);
    out.push(single(b, &[2, 4, 5, 3], 23));

    // Concat along channels.
    let mut b = builder("concat", 13, 3);
    let x = b.input("x", 3);
    let a = b.conv("a", &x, 2, 3, 1, 1, true);
    let c = b.conv("c", &x, 4, 1, 1, 1, false);
    let cat = b.concat("cat", &[&a, &x, &c]);
    b.output(&cat);
    out.push(single(b, &[1, 3, 4, 6], 24));

    out
}

fn load(g: &Graph, opts: &InferOptions) -> Model {
    let bytes = to_onnx_bytes(g).unwrap();
    Model::from_bytes(&bytes, &g.name, opts).unwrap()
}

/// Max abs difference per output; panics on count or shape mismatch.
fn diffs(name: &str, got: &[Tensor], want: &[Tensor]) -> Vec<f32> {
    assert_eq!(got.len(), want.len(), "{name}: output count");
    got.iter()
        .zip(want)
        .map(|(g, w)| {
            assert_eq!(g.shape, w.shape, "{name}: output shape");
            g.max_abs_diff(w).unwrap()
        })
        .collect()
}

#[test]
fn every_op_matches_the_reference_on_tract() {
    let opts = InferOptions::default();
    for case in cases() {
        let name = &case.graph.name;
        let model = load(&case.graph, &opts);
        assert_eq!(model.backend(), "tract");
        let got = model.run(&case.inputs).unwrap();
        let want = crate::reference::run(&case.graph, &case.inputs).unwrap();
        for (i, d) in diffs(name, &got, &want).into_iter().enumerate() {
            assert!(d < TOL, "{name} output {i}: max abs diff {d}");
        }
        // A second run hits the plan cache and gives the same bits.
        assert_eq!(model.run(&case.inputs).unwrap(), got, "{name}: rerun");
    }
}

#[test]
fn reference_comparison_can_fail() {
    // A perturbed parameter after export must show up as a difference.
    let case = cases().swap_remove(0);
    let model = load(&case.graph, &InferOptions::default());
    let mut g = case.graph.clone();
    g.params.get_mut("c.weight").unwrap().data[0] += 0.5;
    let got = model.run(&case.inputs).unwrap();
    let want = crate::reference::run(&g, &case.inputs).unwrap();
    assert!(diffs("perturbed", &got, &want)[0] > 1e-2);
}

#[test]
fn new_shapes_get_new_plans_and_the_cache_is_bounded() {
    let mut b = builder("relu", 1, 2);
    let x = b.input("x", 2);
    let r = b.relu("r", &x);
    b.output(&r);
    let g = b.finish().unwrap();
    let bytes = to_onnx_bytes(&g).unwrap();
    let proto = crate::onnx::decode_model(&bytes, Path::new("relu")).unwrap();
    let engine = tract::TractEngine::new(&proto, Path::new("relu")).unwrap();
    for w in 1..=tract::PLAN_CACHE_SIZE + 2 {
        let t = random(&[1, 2, 2, w], w as u64);
        let out = engine.run(std::slice::from_ref(&t)).unwrap();
        let want: Vec<f32> = t.data.iter().map(|v| v.max(0.0)).collect();
        assert_eq!(out[0].shape, t.shape);
        assert_eq!(out[0].data, want);
    }
    assert_eq!(engine.cached_plans(), tract::PLAN_CACHE_SIZE);
}

#[test]
fn models_are_shared_across_threads() {
    fn send_sync<T: Send + Sync>() {}
    send_sync::<Model>();
    let case = cases().swap_remove(0);
    let model = load(&case.graph, &InferOptions::default());
    let want = model.run(&case.inputs).unwrap();
    std::thread::scope(|s| {
        let hs: Vec<_> = (0..2)
            .map(|_| s.spawn(|| model.run(&case.inputs).unwrap()))
            .collect();
        for h in hs {
            assert_eq!(h.join().unwrap(), want);
        }
    });
}

#[test]
fn load_from_file_and_contract() {
    let case = cases().swap_remove(0);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m.onnx");
    crate::onnx::write_onnx(&case.graph, &path).unwrap();
    let model = Model::load(&path, &InferOptions::default()).unwrap();
    assert_eq!(model.contract(), &case.graph.contract);
    assert_eq!(model.input_names(), vec!["x"]);
    assert!(model.name().ends_with("m.onnx"));
    let missing = dir.path().join("missing.onnx");
    assert!(matches!(
        Model::load(&missing, &InferOptions::default()).unwrap_err(),
        Error::Io { .. }
    ));
}

#[test]
fn bad_model_bytes_are_model_errors() {
    let opts = InferOptions::default();
    let e = Model::from_bytes(b"\x08\xffnot onnx at all", "junk.onnx", &opts).unwrap_err();
    assert!(matches!(e, Error::Model { .. }), "{e}");
    assert!(e.to_string().contains("junk.onnx"), "{e}");
    let bytes = to_onnx_bytes(&cases().swap_remove(0).graph).unwrap();
    for cut in [bytes.len() / 3, bytes.len() - 7] {
        let e = Model::from_bytes(&bytes[..cut], "cut.onnx", &opts).unwrap_err();
        assert!(matches!(e, Error::Model { .. }), "cut at {cut}: {e}");
    }
}

#[test]
fn inputs_are_checked_against_the_contract() {
    let mut b = GraphBuilder::new("checked", 1, contract(vec![spec("x", 3, 8)]));
    let x = b.input("x", 3);
    let r = b.relu("r", &x);
    b.output(&r);
    let model = load(&b.finish().unwrap(), &InferOptions::default());
    assert!(model.run(&[random(&[1, 3, 16, 8], 1)]).is_ok());
    let bad = |inputs: &[Tensor], needle: &str| {
        let e = model.run(inputs).unwrap_err();
        assert!(matches!(e, Error::Input { .. }), "{e}");
        let msg = e.to_string();
        assert!(msg.contains("checked") && msg.contains(needle), "{msg}");
    };
    bad(&[random(&[1, 4, 16, 8], 1)], "expected 3, got 4");
    bad(&[random(&[1, 3, 12, 8], 1)], "multiple of 8, got 12");
    bad(&[random(&[1, 3, 16, 9], 1)], "multiple of 8, got 9");
    bad(&[random(&[3, 16, 8], 1)], "rank 4");
    bad(&[], "expected 1 input");
    bad(
        &[random(&[1, 3, 8, 8], 1), random(&[1, 3, 8, 8], 2)],
        "expected 1 input",
    );
    let short = Tensor {
        shape: vec![1, 3, 8, 8],
        data: vec![0.0; 5],
    };
    bad(&[short], "needs 192 values");
    bad(&[Tensor::zeros(vec![0, 3, 8, 8])], "dimension 0");
}

#[test]
fn backend_names_parse_and_print() {
    assert_eq!("tract".parse::<BackendKind>().unwrap(), BackendKind::Tract);
    assert_eq!(
        "onnxruntime".parse::<BackendKind>().unwrap(),
        BackendKind::OnnxRuntime
    );
    assert_eq!("ORT".parse::<BackendKind>().unwrap(), BackendKind::OnnxRuntime);
    assert!(matches!(
        "cuda".parse::<BackendKind>().unwrap_err(),
        Error::Param { .. }
    ));
    assert_eq!(BackendKind::OnnxRuntime.to_string(), "onnxruntime");
    assert_eq!(BackendKind::Tract.to_string(), "tract");
    assert_eq!(InferOptions::default().backend, BackendKind::Tract);
}

#[test]
fn a_missing_ort_library_is_a_clear_error() {
    let opts = InferOptions {
        backend: BackendKind::OnnxRuntime,
        threads: 0,
        ort_library: Some(PathBuf::from("/nonexistent/libonnxruntime.so.1")),
    };
    let e = ort_library_path(&opts).unwrap_err();
    assert!(matches!(e, Error::OnnxRuntime(_)), "{e}");
    assert!(e.to_string().contains("/nonexistent/libonnxruntime.so.1"), "{e}");
    assert!(e.to_string().contains("pip install onnxruntime"), "{e}");
    let g = cases().swap_remove(0).graph;
    let e = Model::from_bytes(&to_onnx_bytes(&g).unwrap(), "m", &opts).unwrap_err();
    assert!(matches!(e, Error::OnnxRuntime(_)), "{e}");
}

/// The ONNX Runtime library from the environment, or None (with a message).
#[cfg(feature = "onnxruntime")]
fn ort_lib() -> Option<PathBuf> {
    match ort_library_path(&InferOptions::default()) {
        Ok(p) => Some(p),
        Err(e) => {
            eprintln!("skipping the ONNX Runtime test: {e}");
            None
        }
    }
}

#[cfg(feature = "onnxruntime")]
#[test]
fn onnxruntime_matches_tract_and_the_reference() {
    let Some(lib) = ort_lib() else { return };
    for threads in [0, 2] {
        let ort_opts = InferOptions {
            backend: BackendKind::OnnxRuntime,
            threads,
            ort_library: Some(lib.clone()),
        };
        for case in cases() {
            let name = &case.graph.name;
            let ort_model = load(&case.graph, &ort_opts);
            assert_eq!(ort_model.backend(), "onnxruntime");
            let got = ort_model.run(&case.inputs).unwrap();
            let tract_out = load(&case.graph, &InferOptions::default())
                .run(&case.inputs)
                .unwrap();
            let want = crate::reference::run(&case.graph, &case.inputs).unwrap();
            for (i, d) in diffs(name, &got, &tract_out).into_iter().enumerate() {
                assert!(d < TOL, "{name} output {i}: ort vs tract {d}");
            }
            for (i, d) in diffs(name, &got, &want).into_iter().enumerate() {
                assert!(d < TOL, "{name} output {i}: ort vs reference {d}");
            }
        }
    }
}

#[cfg(feature = "onnxruntime")]
#[test]
fn onnxruntime_loads_one_library_per_process() {
    let Some(lib) = ort_lib() else { return };
    super::ort::ensure_loaded(&lib).unwrap();
    super::ort::ensure_loaded(&lib).unwrap();
    let other = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml");
    let e = super::ort::ensure_loaded(&other).unwrap_err();
    assert!(matches!(e, Error::OnnxRuntime(_)), "{e}");
}

#[cfg(feature = "onnxruntime")]
#[test]
fn onnxruntime_checks_inputs_and_runs_from_threads() {
    let Some(lib) = ort_lib() else { return };
    let opts = InferOptions {
        backend: BackendKind::OnnxRuntime,
        threads: 1,
        ort_library: Some(lib),
    };
    let case = cases().swap_remove(0);
    let model = load(&case.graph, &opts);
    let e = model.run(&[random(&[1, 4, 6, 7], 1)]).unwrap_err();
    assert!(matches!(e, Error::Input { .. }), "{e}");
    let want = model.run(&case.inputs).unwrap();
    std::thread::scope(|s| {
        let hs: Vec<_> = (0..2)
            .map(|_| s.spawn(|| model.run(&case.inputs).unwrap()))
            .collect();
        for h in hs {
            assert_eq!(h.join().unwrap(), want);
        }
    });
}

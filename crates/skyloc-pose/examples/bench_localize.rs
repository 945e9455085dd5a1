//! Per-frame time of `skyloc localize` with the shipped models: enhance +
//! retrieve + rendered views + regress (the "without ICP" budget:
//! at most 100 ms with ONNX Runtime), the same without the views (timed in
//! alternation with it), and ICP reported separately, on tract and
//! (feature `onnxruntime`, `SKYLOC_ORT_LIB`) ONNX Runtime, 1 and 2 threads.
//!
//! `cargo run -p skyloc-pose --example bench_localize [--features
//! onnxruntime] -- [FRAMES]`. The frame is a 512 x 384 synthetic image
//! (dark, so the enhancer runs: the worst case) with a depth image of a
//! wavy terrain; the map has 1,344 tiles (the built-in map's count), the
//! shipped rendered-view database and a 250,000-point terrain cloud. The dev profile builds the models' engines
//! and this crate at opt-level 3.

use std::time::Instant;

use skyloc_core::camera::Intrinsics;
use skyloc_core::pose::{Pose, Quat};
use skyloc_core::raster::Raster;
use skyloc_enhance::{EnhanceParams, Enhancer};
use skyloc_icp::{IcpParams, Method, Target};
use skyloc_nn::Tensor;
use skyloc_nn::infer::{BackendKind, InferOptions};
use skyloc_nn::rng::SplitMix64;
use skyloc_pose::Result;
use skyloc_pose::data::Rgb;
use skyloc_pose::localize::{
    DEFAULT_LOW_LIGHT_LUMINANCE, FrameInput, LocalizeParams, Localizer, MapIndex, NADIR_NORTH_UP,
    Tile,
};

const WIDTH: usize = 512;
const HEIGHT: usize = 384;
const TILES: usize = 1344;
const DIM: usize = 256;
const DEFAULT_FRAMES: usize = 10;
const GRID: i32 = 250;
const CELL_M: f64 = 2.0;

fn height(x: f64, y: f64) -> f64 {
    6.0 * (x / 45.0).sin() * (y / 60.0).cos() + 0.03 * x
}

fn main() -> Result<()> {
    let frames: usize = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(DEFAULT_FRAMES);
    let mut rng = SplitMix64::new(5);
    let mut desc = Vec::with_capacity(TILES * DIM);
    for _ in 0..TILES {
        let v: Vec<f32> = (0..DIM).map(|_| rng.normal() as f32).collect();
        let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
        desc.extend(v.iter().map(|x| x / n));
    }
    let side = (TILES as f64).sqrt().ceil() as usize;
    let tiles: Vec<Tile> = (0..TILES)
        .map(|i| {
            let (c, r) = ((i % side) as f64, (i / side) as f64);
            Tile {
                name: format!("{i}.png"),
                min: [c * 20.0 - 400.0, r * 20.0 - 400.0],
                max: [c * 20.0 - 380.0, r * 20.0 - 380.0],
            }
        })
        .collect();
    let mut cloud = Vec::new();
    for i in -GRID..GRID {
        for j in -GRID..GRID {
            let (x, y) = (f64::from(i) * CELL_M, f64::from(j) * CELL_M);
            cloud.push([x, y, height(x, y)]);
        }
    }
    let t = Instant::now();
    let target = Target::new(
        &cloud,
        &IcpParams::new(Method::PointToPlane).target_options(),
    )?;
    println!(
        "map cloud: {} points prepared in {:.2} s",
        cloud.len(),
        t.elapsed().as_secs_f64()
    );
    let map = MapIndex {
        tiles,
        descriptors: Tensor::new(vec![TILES, DIM], desc)?,
        cloud: Some(target),
    };
    let k = Intrinsics::from_fov(WIDTH as u32, HEIGHT as u32, 60.0)?;
    let [w, x, y, z] = NADIR_NORTH_UP;
    let pose = Pose::from_rotation_and_center(Quat::new(w, x, y, z)?, [0.0, 0.0, 150.0]);
    let depth = Raster::new(
        WIDTH,
        HEIGHT,
        1,
        (0..WIDTH * HEIGHT)
            .map(|i| {
                let ray = k.unproject([(i % WIDTH) as f64 + 0.5, (i / WIDTH) as f64 + 0.5]);
                let s = 150.0 / ray[2];
                let (gx, gy) = (ray[0] * s, -ray[1] * s);
                (150.0 - height(gx, gy)) as f32
            })
            .collect(),
    )?;
    let frame = FrameInput {
        name: "bench".into(),
        image: Rgb {
            width: WIDTH,
            height: HEIGHT,
            data: (0..WIDTH * HEIGHT * 3)
                .map(|_| (rng.uniform() * 40.0) as u8)
                .collect(),
        },
        depth: Some(depth),
        intrinsics: Some(k),
        distortion: Default::default(),
        prior: Some(pose),
    };
    let views = skyloc_pose::builtin::views()?;
    let mut backends = vec![BackendKind::Tract];
    if cfg!(feature = "onnxruntime") {
        backends.push(BackendKind::OnnxRuntime);
    }
    println!(
        "{frames} frames of {WIDTH}x{HEIGHT}, {TILES} tiles, {} rendered views",
        views.len()
    );
    println!(
        "| backend | threads | enhance + retrieve + views + regress ms/frame | the same without views | ICP ms/frame |"
    );
    println!("|---|---|---|---|---|");
    for b in backends {
        for threads in [1, 2] {
            let opts = InferOptions {
                backend: b,
                threads,
                ..InferOptions::default()
            };
            let models = (|| -> Result<_> {
                Ok((
                    skyloc_pose::builtin::regressor(&opts)?,
                    skyloc_features::builtin::model(&opts)?,
                    Enhancer::builtin(
                        &opts,
                        EnhanceParams {
                            gate_luminance: DEFAULT_LOW_LIGHT_LUMINANCE,
                            ..EnhanceParams::default()
                        },
                    )?,
                ))
            })();
            let (reg, features, enhancer) = match models {
                Ok(m) => m,
                Err(e) => {
                    println!("| {b:?} | {threads} | skipped ({e}) | |");
                    continue;
                }
            };
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .map_err(|e| skyloc_pose::Error::param("threads", e.to_string()))?;
            let size = skyloc_features::builtin::input_size()?;
            let (mut fast, mut no_views, mut icp) = (0.0, 0.0, 0.0);
            pool.install(|| -> Result<()> {
                // Regression + ICP from the prior: the ICP time of a frame.
                let run = |params: LocalizeParams, with_views: bool| -> Result<_> {
                    Localizer {
                        params,
                        regressor: Some(&reg),
                        features: Some((&features, size)),
                        enhancer: Some(&enhancer),
                        map: &map,
                        views: with_views.then_some(&views),
                        matcher: None,
                    }
                    .localize(&frame)
                };
                run(LocalizeParams::default(), true)?;
                let no_icp = || LocalizeParams {
                    icp: false,
                    ..LocalizeParams::default()
                };
                // Alternating, so load that comes and goes hits both alike.
                for _ in 0..frames {
                    fast += run(no_icp(), true)?.ms_without_icp;
                    no_views += run(no_icp(), false)?.ms_without_icp;
                    let r = run(
                        LocalizeParams {
                            coarse_from_prior: true,
                            ..LocalizeParams::default()
                        },
                        true,
                    )?;
                    icp += r.icp.map_or(0.0, |s| s.seconds * 1e3);
                }
                Ok(())
            })?;
            println!(
                "| {b:?} | {threads} | {:.1} | {:.1} | {:.1} |",
                fast / frames as f64,
                no_views / frames as f64,
                icp / frames as f64
            );
        }
    }
    Ok(())
}

//! The shipped EffiVGG model: the fused (deploy) graph produced by
//! `skyloc train features` on a procedural skyloc-dataset folder, with its
//! training configuration and results (`crates/skyloc-features/model/`).

use skyloc_nn::infer::{InferOptions, Model};

use skyloc_nn::Graph;

use crate::model::{EffiVggParams, build_deploy_skeleton};
#[cfg(feature = "train")]
use crate::train::TrainFeaturesReport;
use crate::{Error, Result};

/// The shipped fused model (ONNX).
pub const MODEL: &[u8] = include_bytes!("../model/effivgg.onnx");
/// Its training configuration (`TrainFeaturesParams` as JSON).
pub const CONFIG: &str = include_str!("../model/config.json");
/// Its training report (`TrainFeaturesReport` as JSON).
pub const METRICS: &str = include_str!("../model/metrics.json");
/// Name of the shipped model in messages.
pub const NAME: &str = "builtin:effivgg.onnx";

/// Loads the shipped model.
pub fn model(opts: &InferOptions) -> Result<Model> {
    Ok(Model::from_bytes(MODEL, NAME, opts)?)
}

/// The input side the shipped model was trained at.
pub fn input_size() -> Result<usize> {
    let c: serde_json::Value = serde_json::from_str(CONFIG).map_err(Error::train)?;
    c["size"]
        .as_u64()
        .map(|s| s as usize)
        .ok_or_else(|| Error::train("model/config.json has no size"))
}

/// The architecture of the shipped model (from its configuration).
pub fn params() -> Result<EffiVggParams> {
    let c: serde_json::Value = serde_json::from_str(CONFIG).map_err(Error::train)?;
    serde_json::from_value(c["net"].clone()).map_err(Error::train)
}

/// The shipped deploy graph itself (the fused skeleton with the ONNX
/// initializers as parameters), e.g. to prune it to its stage outputs
/// ([`crate::model::stage_output_names`]) and put another head on it.
pub fn graph() -> Result<Graph> {
    let p = params()?;
    let mut g = build_deploy_skeleton(&p)?;
    let init = skyloc_nn::onnx::read_initializers(MODEL, std::path::Path::new(NAME))?;
    for (name, t) in g.params.iter_mut() {
        let src = init.get(name).ok_or_else(|| Error::Graph {
            graph: NAME.into(),
            reason: format!("initializer {name} missing"),
        })?;
        if src.shape != t.shape {
            return Err(Error::Graph {
                graph: NAME.into(),
                reason: format!(
                    "initializer {name}: shape {:?}, want {:?}",
                    src.shape, t.shape
                ),
            });
        }
        *t = src.clone();
    }
    Ok(g)
}

/// The shipped training report (feature `train`: its type is the training
/// run's).
#[cfg(feature = "train")]
pub fn report() -> Result<TrainFeaturesReport> {
    serde_json::from_str(METRICS).map_err(Error::train)
}

#[cfg(test)]
mod tests {
    use super::*;
    use skyloc_nn::Tensor;
    use skyloc_nn::rng::SplitMix64;

    #[test]
    fn the_shipped_model_embeds_and_its_report_holds() {
        let m = model(&InferOptions::default()).unwrap();
        assert_eq!(m.contract().task, crate::model::TASK);
        let s = input_size().unwrap();
        let mut rng = SplitMix64::new(4);
        let x = Tensor::new(
            vec![2, 3, s, s],
            (0..2 * 3 * s * s).map(|_| rng.normal() as f32).collect(),
        )
        .unwrap();
        let d = m.run(std::slice::from_ref(&x)).unwrap().swap_remove(0);
        assert_eq!(d.shape, vec![2, 256]);
        for row in d.data.chunks(256) {
            let n: f32 = row.iter().map(|v| v * v).sum();
            assert!((n - 1.0).abs() < 1e-4, "{n}");
        }
        // The shipped results: R@1 at least 3x both baselines, and the
        // fused graph equal to the multi-branch one.
        #[cfg(feature = "train")]
        {
            let r = report().unwrap();
            let r1 = |m: &str| r.results.iter().find(|x| x.method == m).unwrap().r1;
            let trained = r1("EffiVGG trained");
            assert!(trained >= 3.0 * r1("EffiVGG untrained"), "{r:?}");
            assert!(trained >= 3.0 * r1("raw pixels 16x16"), "{r:?}");
            assert!(r.reparam_max_abs_diff < 1e-4);
        }

        // The graph rebuilt from the ONNX initializers is the same model.
        let g = graph().unwrap();
        let want = m.run(std::slice::from_ref(&x)).unwrap().swap_remove(0);
        let got = skyloc_nn::reference::run(&g, &[x]).unwrap().swap_remove(0);
        assert!(want.max_abs_diff(&got).unwrap() < 1e-4);
    }
}

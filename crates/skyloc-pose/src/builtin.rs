//! The shipped pose model: `skyloc train pose` on rendered flights over the
//! built-in procedural map (`skyloc sim flight` defaults: scene seed 7,
//! 3 km x 3 km), with its training parameters and results
//! (`crates/skyloc-pose/model/`). An absolute pose regressor knows one
//! map: for another map, train one with `skyloc train pose`.

use skyloc_nn::infer::InferOptions;

use crate::Result;
use crate::regress::PoseRegressor;
#[cfg(feature = "train")]
use crate::train::TrainPoseReport;
use crate::views::ViewIndex;

/// The shipped model (ONNX: the shipped EffiVGG backbone + the pose head).
pub const MODEL: &[u8] = include_bytes!("../model/pose.onnx");
/// Its training parameters (`TrainPoseParams` as JSON).
pub const CONFIG: &str = include_str!("../model/config.json");
/// Its training report (`TrainPoseReport` as JSON).
pub const METRICS: &str = include_str!("../model/metrics.json");
/// Name of the shipped model in messages.
pub const NAME: &str = "builtin:pose.onnx";
/// The shipped rendered-view database of the same map
/// (`skyloc train views`): descriptors.
pub const VIEWS_NPY: &[u8] = include_bytes!("../model/views.npy");
/// Its poses and provenance.
pub const VIEWS_JSON: &[u8] = include_bytes!("../model/views.json");
/// Name of the shipped view database in messages.
pub const VIEWS_NAME: &str = "builtin:views";

/// Loads the shipped model.
pub fn regressor(opts: &InferOptions) -> Result<PoseRegressor> {
    PoseRegressor::from_bytes(MODEL, NAME, opts)
}

/// Loads the shipped view database.
pub fn views() -> Result<ViewIndex> {
    ViewIndex::from_parts(VIEWS_JSON, VIEWS_NPY, std::path::Path::new(VIEWS_NAME))
}

/// The shipped training report (feature `train`: its type is the training
/// run's).
#[cfg(feature = "train")]
pub fn report() -> Result<TrainPoseReport> {
    serde_json::from_str(METRICS).map_err(crate::Error::train)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::Rgb;

    #[test]
    fn the_shipped_model_regresses_unit_poses_and_its_report_holds() {
        let r = regressor(&InferOptions::default()).unwrap();
        let img = Rgb {
            width: 256,
            height: 192,
            data: (0..256 * 192 * 3).map(|i| (i * 7 % 251) as u8).collect(),
        };
        let p = r.predict(&[img]).unwrap();
        assert_eq!(p.len(), 1);
        assert!(p[0].rotation.w() >= 0.0);
        #[cfg(feature = "train")]
        {
            let rep = report().unwrap();
            let row = |c: &str| {
                rep.results
                    .iter()
                    .find(|x| x.condition == c)
                    .unwrap_or_else(|| panic!("no {c} row"))
            };
            // The shipped results: held-out day and night, and training frames.
            let day = row("day");
            assert_eq!(day.localised, day.frames);
            assert!(day.rmse_m.is_finite());
            assert!(row("night").rmse_m.is_finite());
            let train = row("day (training frames)");
            assert!(train.rmse_m <= day.rmse_m, "{train:?} {day:?}");
            assert!(train.median_m < 100.0, "{train:?}");
        }
        // Produced by `skyloc train pose` with its defaults (threads aside).
        // The shipped views were embedded by the shipped EffiVGG.
        let v = views().unwrap();
        v.check_model(
            skyloc_features::builtin::MODEL,
            skyloc_features::builtin::input_size().unwrap(),
            VIEWS_NAME,
        )
        .unwrap();
        assert!(v.len() >= 1000, "{}", v.len());
        #[cfg(feature = "train")]
        {
            let shipped: crate::train::TrainPoseParams = serde_json::from_str(CONFIG).unwrap();
            assert_eq!(
                shipped,
                crate::train::TrainPoseParams {
                    threads: shipped.threads,
                    ..crate::train::TrainPoseParams::default()
                }
            );
        }
    }
}

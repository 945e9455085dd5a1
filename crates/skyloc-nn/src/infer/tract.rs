//! The tract backend: the model is parsed once; per distinct set of input
//! shapes it is specialised (concrete input facts), optimised and made
//! runnable, and the plan is cached.

use std::collections::VecDeque;
use std::path::Path;
use std::sync::{Arc, Mutex};

use tract_onnx::pb::ModelProto;
use tract_onnx::prelude::{
    DatumType, Framework, InferenceFact, InferenceModel, InferenceModelExt, IntoRunnable,
    IntoTValue, TVec, TypedRunnableModel,
};

use super::Engine;
use crate::tensor::Tensor;
use crate::{Error, Result};

/// Backend name.
const BACKEND: &str = "tract";
/// Plans kept per model (distinct input shape sets); the oldest is evicted.
pub(crate) const PLAN_CACHE_SIZE: usize = 8;

type Plan = Arc<TypedRunnableModel>;
type Shapes = Vec<Vec<usize>>;

fn infer_err(e: impl std::fmt::Display) -> Error {
    Error::Inference {
        backend: BACKEND,
        reason: format!("{e:#}"),
    }
}

/// A model parsed by tract, with its plans by input shapes.
pub(crate) struct TractEngine {
    model: InferenceModel,
    plans: Mutex<VecDeque<(Shapes, Plan)>>,
}

impl std::fmt::Debug for TractEngine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let cached = self.plans.lock().map(|p| p.len()).unwrap_or(0);
        f.debug_struct("TractEngine")
            .field("inputs", &self.model.inputs.len())
            .field("cached_plans", &cached)
            .finish()
    }
}

impl TractEngine {
    /// Parses `proto`; `path` names the model in errors.
    pub(crate) fn new(proto: &ModelProto, path: &Path) -> Result<Self> {
        let model = tract_onnx::onnx()
            .model_for_proto_model(proto)
            .map_err(|e| Error::Model {
                path: path.to_path_buf(),
                reason: format!("tract cannot parse it: {e:#}"),
            })?;
        Ok(Self {
            model,
            plans: Mutex::new(VecDeque::new()),
        })
    }

    /// Number of cached plans.
    #[cfg(test)]
    pub(crate) fn cached_plans(&self) -> usize {
        self.plans.lock().map(|p| p.len()).unwrap_or(0)
    }

    fn plan(&self, shapes: &Shapes) -> Result<Plan> {
        {
            let plans = self.plans.lock().map_err(infer_err)?;
            if let Some((_, p)) = plans.iter().find(|(s, _)| s == shapes) {
                return Ok(p.clone());
            }
        }
        let mut m = self.model.clone();
        for (i, s) in shapes.iter().enumerate() {
            m.set_input_fact(i, InferenceFact::dt_shape(DatumType::F32, s.clone()))
                .map_err(infer_err)?;
        }
        let plan = m
            .into_optimized()
            .map_err(infer_err)?
            .into_runnable()
            .map_err(infer_err)?;
        let mut plans = self.plans.lock().map_err(infer_err)?;
        if !plans.iter().any(|(s, _)| s == shapes) {
            if plans.len() >= PLAN_CACHE_SIZE {
                plans.pop_front();
            }
            plans.push_back((shapes.clone(), plan.clone()));
        }
        Ok(plan)
    }
}

impl Engine for TractEngine {
    fn backend(&self) -> &'static str {
        BACKEND
    }

    fn run(&self, inputs: &[Tensor]) -> Result<Vec<Tensor>> {
        let shapes: Shapes = inputs.iter().map(|t| t.shape.clone()).collect();
        let plan = self.plan(&shapes)?;
        let values: TVec<_> = inputs
            .iter()
            .map(|t| {
                tract_onnx::prelude::Tensor::from_shape(&t.shape, &t.data)
                    .map(|t| t.into_tvalue())
                    .map_err(infer_err)
            })
            .collect::<Result<_>>()?;
        let outputs = plan.run(values).map_err(infer_err)?;
        outputs
            .iter()
            .map(|v| {
                let v = v
                    .cast_to::<f32>()
                    .map_err(infer_err)?;
                let view = v.try_as_plain_ram().map_err(infer_err)?;
                let data = view.as_slice::<f32>().map_err(infer_err)?.to_vec();
                Tensor::new(v.shape().to_vec(), data)
            })
            .collect()
    }
}

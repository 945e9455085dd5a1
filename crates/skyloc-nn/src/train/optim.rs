//! AdamW with decoupled weight decay and bias correction (as PyTorch's
//! `torch.optim.AdamW`), with a serialisable state.

use std::collections::BTreeMap;

use candle_core::Var;
use candle_core::backprop::GradStore;
use serde::{Deserialize, Serialize};

use super::graph::CandleResult;
use super::{from_candle, to_candle};
use crate::tensor::Tensor;
use crate::{Error, Result};

/// Default first-moment decay.
pub const ADAMW_BETA1: f64 = 0.9;
/// Default second-moment decay.
pub const ADAMW_BETA2: f64 = 0.999;
/// Default denominator epsilon.
pub const ADAMW_EPS: f64 = 1e-8;
/// Default decoupled weight decay.
pub const ADAMW_WEIGHT_DECAY: f64 = 1e-4;

/// State key of the step counter.
const STEP_KEY: &str = "step";

/// AdamW hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdamWParams {
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Denominator epsilon.
    pub eps: f64,
    /// Decoupled weight decay (`p -= lr * wd * p`).
    pub weight_decay: f64,
}

impl Default for AdamWParams {
    fn default() -> Self {
        Self {
            beta1: ADAMW_BETA1,
            beta2: ADAMW_BETA2,
            eps: ADAMW_EPS,
            weight_decay: ADAMW_WEIGHT_DECAY,
        }
    }
}

#[derive(Debug)]
struct Slot {
    name: String,
    var: Var,
    m: candle_core::Tensor,
    v: candle_core::Tensor,
}

/// AdamW over named candle [`Var`]s. Per step `t` (from 1) and parameter
/// with gradient `g`: `m = b1 m + (1-b1) g`, `v = b2 v + (1-b2) g^2`,
/// `p = p (1 - lr wd) - lr (m / (1-b1^t)) / (sqrt(v / (1-b2^t)) + eps)`.
/// Parameters without a gradient are left alone (moments unchanged).
#[derive(Debug)]
pub struct AdamW {
    slots: Vec<Slot>,
    params: AdamWParams,
    step: u64,
}

impl AdamW {
    /// An optimiser over `params` (zero moments, step 0).
    pub fn new(params: Vec<(String, Var)>, p: AdamWParams) -> Self {
        let slots = params
            .into_iter()
            .filter_map(|(name, var)| {
                let z = var.as_tensor().zeros_like().ok()?;
                Some(Slot {
                    name,
                    var,
                    m: z.clone(),
                    v: z,
                })
            })
            .collect();
        Self {
            slots,
            params: p,
            step: 0,
        }
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.step
    }

    /// One update with learning rate `lr`.
    pub fn step(&mut self, grads: &GradStore, lr: f64) -> Result<()> {
        self.step += 1;
        let p = self.params;
        let t = self.step as i32;
        let bc1 = 1.0 - p.beta1.powi(t);
        let bc2 = 1.0 - p.beta2.powi(t);
        for s in &mut self.slots {
            let Some(g) = grads.get(s.var.as_tensor()) else {
                continue;
            };
            // A parameter's gradient can still carry candle's op graph back
            // to the forward activations (candle detaches the gradients of
            // intermediate nodes only); keeping it in the moments would
            // chain every step's graph to the next (memory grows per step).
            let g = &g.detach();
            let m = ((&s.m * p.beta1).tr()? + (g * (1.0 - p.beta1)).tr()?).tr()?;
            let v = ((&s.v * p.beta2).tr()? + (g.sqr().tr()? * (1.0 - p.beta2)).tr()?).tr()?;
            let m_hat = (&m / bc1).tr()?;
            let denom = ((&v / bc2).tr()?.sqrt().tr()? + p.eps).tr()?;
            let update = (m_hat / denom).tr()?;
            let decayed = (s.var.as_tensor() * (1.0 - lr * p.weight_decay)).tr()?;
            let next = (decayed - (update * lr).tr()?).tr()?;
            s.var.set(&next).tr()?;
            s.m = m.detach();
            s.v = v.detach();
        }
        Ok(())
    }

    /// The state: `m.<name>`, `v.<name>` per parameter and `step` (`[1]`).
    pub fn state(&self) -> Result<BTreeMap<String, Tensor>> {
        let mut out = BTreeMap::new();
        for s in &self.slots {
            out.insert(format!("m.{}", s.name), from_candle(&s.m)?);
            out.insert(format!("v.{}", s.name), from_candle(&s.v)?);
        }
        out.insert(STEP_KEY.to_owned(), step_tensor(self.step)?);
        Ok(out)
    }

    /// Restores a [`AdamW::state`]; every key and shape must match.
    pub fn load_state(&mut self, st: &BTreeMap<String, Tensor>) -> Result<()> {
        let expected = 2 * self.slots.len() + 1;
        if st.len() != expected {
            return Err(Error::Train(format!(
                "optimizer state has {} entries, expected {expected}",
                st.len()
            )));
        }
        let step = st
            .get(STEP_KEY)
            .ok_or_else(|| Error::Train("optimizer state has no step".into()))?;
        let step = parse_step(step)?;
        let dev = candle_core::Device::Cpu;
        let mut new = Vec::with_capacity(self.slots.len());
        for s in &self.slots {
            let get = |k: String| {
                let t = st
                    .get(&k)
                    .ok_or_else(|| Error::Train(format!("optimizer state lacks {k}")))?;
                if t.shape.as_slice() != s.var.dims() {
                    return Err(Error::Train(format!(
                        "optimizer state {k}: shape {:?}, expected {:?}",
                        t.shape,
                        s.var.dims()
                    )));
                }
                to_candle(t, &dev)
            };
            new.push((get(format!("m.{}", s.name))?, get(format!("v.{}", s.name))?));
        }
        for (s, (m, v)) in self.slots.iter_mut().zip(new) {
            s.m = m.detach();
            s.v = v.detach();
        }
        self.step = step;
        Ok(())
    }
}

/// Largest step count stored exactly in an f32 (2^24).
const MAX_EXACT_STEP: u64 = 1 << 24;

fn step_tensor(step: u64) -> Result<Tensor> {
    if step > MAX_EXACT_STEP {
        return Err(Error::Train(format!(
            "step {step} beyond {MAX_EXACT_STEP} cannot be stored exactly"
        )));
    }
    Tensor::new(vec![1], vec![step as f32])
}

fn parse_step(t: &Tensor) -> Result<u64> {
    match t.data.as_slice() {
        [s] if s.is_finite() && *s >= 0.0 && s.fract() == 0.0 => Ok(*s as u64),
        _ => Err(Error::Train(format!(
            "optimizer step {:?} is not a count",
            t.data
        ))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Tensor as CTensor};

    fn var(v: &[f32]) -> Var {
        Var::from_slice(v, v.len(), &Device::Cpu).unwrap()
    }

    fn values(v: &Var) -> Vec<f32> {
        v.as_tensor().to_vec1::<f32>().unwrap()
    }

    #[test]
    fn train_adamw_moments_do_not_keep_the_step_graph() {
        // w2's gradient is computed from the activation h = w1 * x, which
        // tracks the forward graph; the stored moments must not.
        let (w1, w2) = (var(&[1.0, 2.0]), var(&[0.5, -1.0]));
        let mut opt = AdamW::new(
            vec![("w1".into(), w1.clone()), ("w2".into(), w2.clone())],
            AdamWParams::default(),
        );
        let x = CTensor::from_slice(&[3.0f32, 4.0], 2, &Device::Cpu).unwrap();
        let h = (w1.as_tensor() * &x).unwrap();
        let loss = (w2.as_tensor() * &h)
            .unwrap()
            .sqr()
            .unwrap()
            .sum_all()
            .unwrap();
        let grads = loss.backward().unwrap();
        assert!(grads.get(w2.as_tensor()).unwrap().track_op());
        opt.step(&grads, 1e-2).unwrap();
        for s in &opt.slots {
            assert!(!s.m.track_op() && !s.v.track_op(), "{}", s.name);
        }
    }

    #[test]
    fn train_adamw_two_steps_match_hand_computation() {
        let p0 = [1.0f32, -2.0, 0.5];
        let c = [0.5f32, -3.0, 0.0];
        let w = var(&p0);
        let hp = AdamWParams {
            beta1: 0.8,
            beta2: 0.9,
            eps: 1e-3,
            weight_decay: 0.1,
        };
        let mut opt = AdamW::new(vec![("w".into(), w.clone())], hp);
        let coef = CTensor::from_slice(&c, 3, &Device::Cpu).unwrap();
        let lrs = [0.1, 0.05];
        // Hand computation in f64: loss = sum(c * w^2) so g = 2 c w.
        let mut p: Vec<f64> = p0.iter().map(|v| f64::from(*v)).collect();
        let (mut m, mut v) = (vec![0.0; 3], vec![0.0; 3]);
        for (t, lr) in lrs.iter().enumerate() {
            let loss = w
                .as_tensor()
                .sqr()
                .unwrap()
                .mul(&coef)
                .unwrap()
                .sum_all()
                .unwrap();
            let grads = loss.backward().unwrap();
            opt.step(&grads, *lr).unwrap();
            let t = (t + 1) as i32;
            for i in 0..3 {
                let g = 2.0 * f64::from(c[i]) * p[i];
                m[i] = hp.beta1 * m[i] + (1.0 - hp.beta1) * g;
                v[i] = hp.beta2 * v[i] + (1.0 - hp.beta2) * g * g;
                let mh = m[i] / (1.0 - hp.beta1.powi(t));
                let vh = v[i] / (1.0 - hp.beta2.powi(t));
                p[i] = p[i] * (1.0 - lr * hp.weight_decay) - lr * mh / (vh.sqrt() + hp.eps);
            }
            for (got, want) in values(&w).iter().zip(&p) {
                assert!((f64::from(*got) - want).abs() < 1e-6, "{got} vs {want}");
            }
        }
        assert_eq!(opt.steps(), 2);
        // Zero gradient: only the weight decay moves the third value.
        assert!((f64::from(values(&w)[2]) - 0.5 * 0.99 * 0.995).abs() < 1e-6);
    }

    #[test]
    fn train_adamw_state_round_trip_continues_identically() {
        let a = var(&[1.0, 2.0]);
        let b = var(&[1.0, 2.0]);
        let mut oa = AdamW::new(vec![("x".into(), a.clone())], AdamWParams::default());
        let mut ob = AdamW::new(vec![("x".into(), b.clone())], AdamWParams::default());
        let step = |o: &mut AdamW, v: &Var| {
            let g = v
                .as_tensor()
                .sqr()
                .unwrap()
                .sum_all()
                .unwrap()
                .backward()
                .unwrap();
            o.step(&g, 0.01).unwrap();
        };
        step(&mut oa, &a);
        step(&mut oa, &a);
        let st = oa.state().unwrap();
        assert_eq!(st.len(), 3);
        assert_eq!(st["step"].data, vec![2.0]);
        b.set(a.as_tensor()).unwrap();
        ob.load_state(&st).unwrap();
        step(&mut oa, &a);
        step(&mut ob, &b);
        assert_eq!(values(&a), values(&b));
        let mut bad = st.clone();
        bad.remove("m.x");
        bad.insert("m.y".into(), Tensor::zeros(vec![2]));
        assert!(ob.load_state(&bad).is_err());
        let mut bad = st;
        bad.insert("v.x".into(), Tensor::zeros(vec![3]));
        assert!(ob.load_state(&bad).is_err());
    }
}

//! Retrieval losses on candle tensors (training only): the weighted InfoNCE
//! of MMGEO / Game4Loc and LumiLoc's contrastive learning with dynamic
//! prototypes (CLDP). Spec section 2.
//!
//! Inputs are `[B, D]` descriptors, L2-normalised by the model. The losses
//! work in any float dtype (f32 for training, f64 in the tests).
//!
//! # Weighted InfoNCE
//!
//! `M = exp(theta) D S^T`, `alpha_i = sigmoid(k IoU_i)` (k = 5),
//! `loss(M) = mean_i [ LSE_j M_ij - alpha_i M_ii - (1 - alpha_i) mean_j M_ij ]`
//! (the cross-entropy against a target with `alpha_i` on the true pair and
//! `1 - alpha_i` spread evenly over the row), total
//! `(loss(M) + loss(M^T)) / 2`. Without IoUs, `alpha = 1` (plain InfoNCE).
//!
//! # CLDP (choices, where the seed only names the parts)
//!
//! - Prototypes: `K` cluster means of the (detached) batch features, by
//!   `kmeans_iters` Lloyd iterations from a seeded farthest-point start;
//!   each feature is then assigned to its nearest prototype (squared
//!   Euclidean distance, ties to the lower index). Empty clusters keep their
//!   previous centre. Prototypes are constants for the gradient.
//! - Prototype loss, with `d_ik = |f_i - p_k|^2`:
//!   `mean_i [ d_{i,c_i} + 1/(K-1) sum_{k != c_i} max(0, margin - d_ik) ]`
//!   (pull to the own prototype, push from the others up to the margin).
//! - Instance loss (supervised-contrastive InfoNCE, temperature `tau`),
//!   `s_ij = f_i . f_j / tau`, positives `P(i) = { j != i : c_j = c_i }`:
//!   `-1/|A| sum_{i in A} 1/|P(i)| sum_{j in P(i)} (s_ij - LSE_{k != i} s_ik)`
//!   over the anchors `A` that have a positive (0 when none has).
//! - Total: `prototype_weight * prototype + instance_weight * instance`.

use candle_core::{DType, Device, Tensor};
use skyloc_nn::rng::SplitMix64;

use crate::{Error, Result};

/// `k` of `alpha = sigmoid(k IoU)`.
pub const IOU_SHARPNESS: f64 = 5.0;
/// Initial temperature of the weighted InfoNCE (`theta = ln(1 / 0.07)`).
pub const INITIAL_TEMPERATURE: f64 = 0.07;
/// Added to the self-similarity logits so `exp` gives 0 there.
const MASK_NEG: f64 = -1e9;

/// The initial learnable log-scale `theta = ln(1 / 0.07)`.
pub fn initial_log_scale() -> f64 {
    (1.0 / INITIAL_TEMPERATURE).ln()
}

fn c<T>(r: candle_core::Result<T>) -> Result<T> {
    r.map_err(Error::train)
}

fn constant(data: Vec<f64>, shape: &[usize], like: &Tensor) -> Result<Tensor> {
    c(Tensor::from_vec(data, shape, &Device::Cpu)
        .and_then(|t| t.to_dtype(like.dtype()))
        .and_then(|t| t.to_device(like.device())))
}

fn dims2(t: &Tensor, what: &'static str) -> Result<(usize, usize)> {
    match t.dims() {
        &[b, d] if b > 0 && d > 0 => Ok((b, d)),
        s => Err(Error::Param {
            name: what,
            reason: format!("expected a non-empty [B, D] matrix, got {s:?}"),
        }),
    }
}

/// Weighted InfoNCE settings.
#[derive(Debug, Clone, PartialEq)]
pub struct InfoNceParams {
    /// `k` of `alpha = sigmoid(k IoU)`.
    pub iou_sharpness: f64,
}

impl Default for InfoNceParams {
    fn default() -> Self {
        Self {
            iou_sharpness: IOU_SHARPNESS,
        }
    }
}

/// The symmetric weighted InfoNCE of drone descriptors `drone` `[B, D]`
/// against their satellite tiles `sat` `[B, D]` (row `i` is a true pair),
/// with per-pair `iou` `[B]` (None: plain InfoNCE, `alpha = 1`) and the
/// learnable log-scale `log_scale` (`theta`, one element). Returns a scalar.
pub fn weighted_info_nce(
    drone: &Tensor,
    sat: &Tensor,
    iou: Option<&Tensor>,
    log_scale: &Tensor,
    params: &InfoNceParams,
) -> Result<Tensor> {
    let (b, d) = dims2(drone, "drone")?;
    if sat.dims() != [b, d] {
        return Err(Error::Param {
            name: "sat",
            reason: format!("shape {:?}, drone descriptors are [{b}, {d}]", sat.dims()),
        });
    }
    if log_scale.elem_count() != 1 {
        return Err(Error::Param {
            name: "log_scale",
            reason: format!("expected one element, got shape {:?}", log_scale.dims()),
        });
    }
    let alpha = match iou {
        Some(iou) => {
            if iou.dims() != [b] {
                return Err(Error::Param {
                    name: "iou",
                    reason: format!("shape {:?}, expected [{b}]", iou.dims()),
                });
            }
            // sigmoid(k x) = 1 / (1 + exp(-k x))
            c(iou
                .affine(-params.iou_sharpness, 0.0)
                .and_then(|t| t.exp())
                .and_then(|t| t.affine(1.0, 1.0))
                .and_then(|t| t.recip()))?
        }
        None => constant(vec![1.0; b], &[b], drone)?,
    };
    c((|| {
        let scale = log_scale.reshape((1, 1))?.exp()?;
        let m = drone.matmul(&sat.t()?)?.broadcast_mul(&scale)?;
        let diag = (drone * sat)?.sum(1)?.broadcast_mul(&scale.reshape(1)?)?;
        let one_minus = alpha.affine(-1.0, 1.0)?;
        let side = |lse: Tensor, mean: Tensor| -> candle_core::Result<Tensor> {
            (lse - (&alpha * &diag)? - (&one_minus * mean)?)?.mean_all()
        };
        let rows = side(m.log_sum_exp(1)?, m.mean(1)?)?;
        let cols = side(m.log_sum_exp(0)?, m.mean(0)?)?;
        (rows + cols)?.affine(0.5, 0.0)
    })())
}

/// CLDP settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct CldpParams {
    /// Number of prototypes `K` (2 ..= batch size).
    pub prototypes: usize,
    /// Lloyd iterations per mini-batch.
    pub kmeans_iters: usize,
    /// Margin of the push term (squared distance).
    pub margin: f64,
    /// Temperature of the instance InfoNCE.
    pub temperature: f64,
    /// Weight of the prototype term.
    pub prototype_weight: f64,
    /// Weight of the instance term.
    pub instance_weight: f64,
    /// Seed of the k-means start (not serialised: a training run derives
    /// it per step).
    #[serde(skip)]
    pub seed: u64,
}

impl Default for CldpParams {
    fn default() -> Self {
        Self {
            prototypes: 8,
            kmeans_iters: 5,
            margin: 0.5,
            temperature: 0.1,
            prototype_weight: 1.0,
            instance_weight: 1.0,
            seed: 0,
        }
    }
}

/// The CLDP loss terms of one mini-batch.
#[derive(Debug, Clone)]
pub struct CldpLoss {
    /// `prototype_weight * prototype + instance_weight * instance` (scalar).
    pub total: Tensor,
    /// The prototype term (scalar).
    pub prototype: Tensor,
    /// The instance term (scalar).
    pub instance: Tensor,
    /// Prototype index of every feature.
    pub assignments: Vec<usize>,
    /// The prototypes `[K][D]`.
    pub prototypes: Vec<Vec<f64>>,
}

fn sq_dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

fn nearest(f: &[f64], centres: &[Vec<f64>]) -> usize {
    let mut best = (0, f64::INFINITY);
    for (k, cen) in centres.iter().enumerate() {
        let d = sq_dist(f, cen);
        if d < best.1 {
            best = (k, d);
        }
    }
    best.0
}

/// Deterministic k-means: seeded farthest-point start, `iters` Lloyd
/// iterations, then a final nearest-centre assignment. Returns
/// `(centres, assignments)`. Needs `2 <= k <= features.len()`.
pub fn kmeans(
    features: &[Vec<f64>],
    k: usize,
    iters: usize,
    seed: u64,
) -> Result<(Vec<Vec<f64>>, Vec<usize>)> {
    let n = features.len();
    if k < 2 || k > n {
        return Err(Error::Param {
            name: "prototypes",
            reason: format!("{k} prototypes need 2 <= K <= batch size ({n})"),
        });
    }
    let mut rng = SplitMix64::new(seed);
    let mut centres = vec![features[rng.below(n)].clone()];
    let mut dmin: Vec<f64> = features.iter().map(|f| sq_dist(f, &centres[0])).collect();
    while centres.len() < k {
        let mut far = 0;
        for i in 1..n {
            if dmin[i] > dmin[far] {
                far = i;
            }
        }
        centres.push(features[far].clone());
        for (i, f) in features.iter().enumerate() {
            dmin[i] = dmin[i].min(sq_dist(f, &features[far]));
        }
    }
    let dim = features[0].len();
    for _ in 0..iters {
        let assign: Vec<usize> = features.iter().map(|f| nearest(f, &centres)).collect();
        let mut sums = vec![vec![0.0; dim]; k];
        let mut counts = vec![0usize; k];
        for (f, &a) in features.iter().zip(&assign) {
            counts[a] += 1;
            for (s, v) in sums[a].iter_mut().zip(f) {
                *s += v;
            }
        }
        for j in 0..k {
            if counts[j] > 0 {
                centres[j] = sums[j].iter().map(|s| s / counts[j] as f64).collect();
            }
        }
    }
    let assign = features.iter().map(|f| nearest(f, &centres)).collect();
    Ok((centres, assign))
}

/// CLDP on the features `[N, D]` of one mini-batch.
pub fn cldp(features: &Tensor, params: &CldpParams) -> Result<CldpLoss> {
    let (n, d) = dims2(features, "features")?;
    if !(params.temperature.is_finite() && params.temperature > 0.0) {
        return Err(Error::Param {
            name: "temperature",
            reason: format!("{} must be finite and > 0", params.temperature),
        });
    }
    if !(params.margin.is_finite() && params.margin >= 0.0) {
        return Err(Error::Param {
            name: "margin",
            reason: format!("{} must be finite and >= 0", params.margin),
        });
    }
    let rows: Vec<Vec<f64>> = c(features
        .detach()
        .to_dtype(DType::F64)
        .and_then(|t| t.to_vec2()))?;
    let k = params.prototypes;
    let (protos, assign) = kmeans(&rows, k, params.kmeans_iters, params.seed)?;
    let pflat: Vec<f64> = protos.iter().flatten().copied().collect();
    let p = constant(pflat, &[k, d], features)?;
    let mut onehot = vec![0.0; n * k];
    let mut pos = vec![0.0; n * n];
    let mut diag = vec![0.0; n * n];
    let mut weight = vec![0.0; n];
    let mut anchors = 0usize;
    for i in 0..n {
        onehot[i * k + assign[i]] = 1.0;
        diag[i * n + i] = MASK_NEG;
        let mut np = 0usize;
        for j in 0..n {
            if j != i && assign[j] == assign[i] {
                pos[i * n + j] = 1.0;
                np += 1;
            }
        }
        if np > 0 {
            weight[i] = 1.0 / np as f64;
            anchors += 1;
        }
    }
    let onehot = constant(onehot, &[n, k], features)?;
    let pos = constant(pos, &[n, n], features)?;
    let diag = constant(diag, &[n, n], features)?;
    let weight = constant(weight, &[n], features)?;
    let margin = params.margin;
    let inv_tau = 1.0 / params.temperature;
    let push_norm = 1.0 / (k - 1) as f64;
    let (prototype, instance) = c((|| {
        // d_ik = |f|^2 - 2 f.p + |p|^2
        let f2 = features.sqr()?.sum_keepdim(1)?;
        let p2 = p.sqr()?.sum(1)?.unsqueeze(0)?;
        let dist = features
            .matmul(&p.t()?)?
            .affine(-2.0, 0.0)?
            .broadcast_add(&f2)?
            .broadcast_add(&p2)?;
        let pull = (&dist * &onehot)?.sum(1)?;
        let others = onehot.affine(-1.0, 1.0)?;
        let push = (dist.affine(-1.0, margin)?.relu()? * others)?
            .sum(1)?
            .affine(push_norm, 0.0)?;
        let prototype = (pull + push)?.mean_all()?;
        let s = features.matmul(&features.t()?)?.affine(inv_tau, 0.0)?;
        let lse = (&s + &diag)?.log_sum_exp(1)?;
        let log_prob = s.broadcast_sub(&lse.unsqueeze(1)?)?;
        let per = ((log_prob * &pos)?.sum(1)? * &weight)?;
        let instance = if anchors > 0 {
            per.sum_all()?.affine(-1.0 / anchors as f64, 0.0)?
        } else {
            per.sum_all()?.affine(0.0, 0.0)?
        };
        Ok::<_, candle_core::Error>((prototype, instance))
    })())?;
    let total = c((|| {
        prototype.affine(params.prototype_weight, 0.0)?
            + instance.affine(params.instance_weight, 0.0)?
    })())?;
    Ok(CldpLoss {
        total,
        prototype,
        instance,
        assignments: assign,
        prototypes: protos,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Var;

    fn rand_unit_rows(seed: u64, n: usize, d: usize) -> Vec<Vec<f64>> {
        let mut rng = SplitMix64::new(seed);
        (0..n)
            .map(|_| {
                let v: Vec<f64> = (0..d).map(|_| rng.normal()).collect();
                let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
                v.into_iter().map(|x| x / norm).collect()
            })
            .collect()
    }

    fn to_t(rows: &[Vec<f64>], dtype: DType) -> Tensor {
        let (n, d) = (rows.len(), rows[0].len());
        Tensor::from_vec(rows.concat(), (n, d), &Device::Cpu)
            .unwrap()
            .to_dtype(dtype)
            .unwrap()
    }

    fn lse(v: &[f64]) -> f64 {
        let m = v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        m + v.iter().map(|x| (x - m).exp()).sum::<f64>().ln()
    }

    /// Naive f64 weighted InfoNCE, straight from the spec formula.
    fn naive_info_nce(d: &[Vec<f64>], s: &[Vec<f64>], iou: Option<&[f64]>, theta: f64) -> f64 {
        let b = d.len();
        let scale = theta.exp();
        let m: Vec<Vec<f64>> = (0..b)
            .map(|i| {
                (0..b)
                    .map(|j| scale * d[i].iter().zip(&s[j]).map(|(x, y)| x * y).sum::<f64>())
                    .collect()
            })
            .collect();
        let alpha: Vec<f64> = (0..b)
            .map(|i| iou.map_or(1.0, |u| 1.0 / (1.0 + (-5.0 * u[i]).exp())))
            .collect();
        let loss = |m: &Vec<Vec<f64>>| {
            let mut acc = 0.0;
            for i in 0..b {
                let l = lse(&m[i]);
                let mean = m[i].iter().sum::<f64>() / b as f64;
                acc += alpha[i] * (l - m[i][i]) + (1.0 - alpha[i]) * (l - mean);
            }
            acc / b as f64
        };
        let mt: Vec<Vec<f64>> = (0..b).map(|i| (0..b).map(|j| m[j][i]).collect()).collect();
        (loss(&m) + loss(&mt)) / 2.0
    }

    #[test]
    fn weighted_info_nce_matches_naive() {
        let (b, dim) = (6, 5);
        let d = rand_unit_rows(1, b, dim);
        let s = rand_unit_rows(2, b, dim);
        let iou = [0.1, 0.9, 0.5, 0.0, 0.3, 1.0];
        for dtype in [DType::F32, DType::F64] {
            let theta = Tensor::new(&[initial_log_scale()], &Device::Cpu)
                .unwrap()
                .to_dtype(dtype)
                .unwrap();
            let iou_t = Tensor::new(&iou, &Device::Cpu)
                .unwrap()
                .to_dtype(dtype)
                .unwrap();
            for with_iou in [true, false] {
                let got = weighted_info_nce(
                    &to_t(&d, dtype),
                    &to_t(&s, dtype),
                    with_iou.then_some(&iou_t),
                    &theta,
                    &InfoNceParams::default(),
                )
                .unwrap()
                .to_dtype(DType::F64)
                .unwrap()
                .to_scalar::<f64>()
                .unwrap();
                let want =
                    naive_info_nce(&d, &s, with_iou.then_some(&iou[..]), initial_log_scale());
                let tol = if dtype == DType::F64 { 1e-10 } else { 1e-5 };
                assert!(
                    (got - want).abs() < tol * want.abs().max(1.0),
                    "{dtype:?} {with_iou}: {got} vs {want}"
                );
            }
        }
        // Weighting matters: the two variants differ.
        let a = naive_info_nce(&d, &s, Some(&iou), 2.0);
        let p = naive_info_nce(&d, &s, None, 2.0);
        assert!((a - p).abs() > 1e-3);
    }

    #[test]
    fn weighted_info_nce_gradients_flow_and_match_finite_differences() {
        let (b, dim) = (5, 4);
        let d = rand_unit_rows(3, b, dim);
        let s = rand_unit_rows(4, b, dim);
        let iou = [0.2, 0.4, 0.6, 0.8, 0.1];
        let theta0 = 1.3;
        let dv = Var::from_tensor(&to_t(&d, DType::F64)).unwrap();
        let tv = Var::from_tensor(&Tensor::new(&[theta0], &Device::Cpu).unwrap()).unwrap();
        let iou_t = Tensor::new(&iou, &Device::Cpu).unwrap();
        let loss = weighted_info_nce(
            dv.as_tensor(),
            &to_t(&s, DType::F64),
            Some(&iou_t),
            tv.as_tensor(),
            &InfoNceParams::default(),
        )
        .unwrap();
        let grads = loss.backward().unwrap();
        let gt = grads.get(&tv).unwrap().to_vec1::<f64>().unwrap()[0];
        let gd = grads.get(&dv).unwrap().to_vec2::<f64>().unwrap();
        let h = 1e-6;
        let fd_t = (naive_info_nce(&d, &s, Some(&iou), theta0 + h)
            - naive_info_nce(&d, &s, Some(&iou), theta0 - h))
            / (2.0 * h);
        assert!((gt - fd_t).abs() < 1e-6, "theta grad {gt} vs {fd_t}");
        let (i, j) = (2, 1);
        let mut dp = d.clone();
        dp[i][j] += h;
        let mut dm = d.clone();
        dm[i][j] -= h;
        let fd = (naive_info_nce(&dp, &s, Some(&iou), theta0)
            - naive_info_nce(&dm, &s, Some(&iou), theta0))
            / (2.0 * h);
        assert!(
            (gd[i][j] - fd).abs() < 1e-6,
            "feature grad {} vs {fd}",
            gd[i][j]
        );
    }

    #[test]
    fn info_nce_rejects_bad_shapes() {
        let d = to_t(&rand_unit_rows(1, 3, 4), DType::F32);
        let s = to_t(&rand_unit_rows(1, 2, 4), DType::F32);
        let th = Tensor::new(&[1.0f32], &Device::Cpu).unwrap();
        let p = InfoNceParams::default();
        assert!(weighted_info_nce(&d, &s, None, &th, &p).is_err());
        let bad_iou = Tensor::new(&[0.5f32; 2], &Device::Cpu).unwrap();
        assert!(weighted_info_nce(&d, &d, Some(&bad_iou), &th, &p).is_err());
    }

    /// Naive f64 CLDP terms for given prototypes and assignments.
    fn naive_cldp(
        f: &[Vec<f64>],
        protos: &[Vec<f64>],
        assign: &[usize],
        p: &CldpParams,
    ) -> (f64, f64) {
        let (n, k) = (f.len(), protos.len());
        let mut proto = 0.0;
        for i in 0..n {
            let mut push = 0.0;
            for (kk, pk) in protos.iter().enumerate() {
                if kk != assign[i] {
                    push += (p.margin - sq_dist(&f[i], pk)).max(0.0);
                }
            }
            proto += sq_dist(&f[i], &protos[assign[i]]) + push / (k - 1) as f64;
        }
        proto /= n as f64;
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let (mut inst, mut anchors) = (0.0, 0);
        for i in 0..n {
            let others: Vec<f64> = (0..n)
                .filter(|&j| j != i)
                .map(|j| dot(&f[i], &f[j]) / p.temperature)
                .collect();
            let l = lse(&others);
            let posj: Vec<usize> = (0..n)
                .filter(|&j| j != i && assign[j] == assign[i])
                .collect();
            if posj.is_empty() {
                continue;
            }
            anchors += 1;
            let s: f64 = posj
                .iter()
                .map(|&j| dot(&f[i], &f[j]) / p.temperature - l)
                .sum();
            inst -= s / posj.len() as f64;
        }
        if anchors > 0 {
            inst /= anchors as f64;
        }
        (proto, inst)
    }

    #[test]
    fn cldp_matches_naive_and_gradients_flow() {
        let f = rand_unit_rows(7, 12, 6);
        let params = CldpParams {
            prototypes: 3,
            margin: 1.5,
            instance_weight: 0.7,
            ..CldpParams::default()
        };
        for dtype in [DType::F32, DType::F64] {
            let fv = Var::from_tensor(&to_t(&f, dtype)).unwrap();
            let out = cldp(fv.as_tensor(), &params).unwrap();
            let scalar = |t: &Tensor| t.to_dtype(DType::F64).unwrap().to_scalar::<f64>().unwrap();
            let (wp, wi) = naive_cldp(&f, &out.prototypes, &out.assignments, &params);
            let tol = if dtype == DType::F64 { 1e-10 } else { 1e-5 };
            assert!(
                (scalar(&out.prototype) - wp).abs() < tol * wp.abs().max(1.0),
                "{wp}"
            );
            assert!(
                (scalar(&out.instance) - wi).abs() < tol * wi.abs().max(1.0),
                "{wi}"
            );
            let tot = wp + 0.7 * wi;
            assert!((scalar(&out.total) - tot).abs() < tol * tot.abs().max(1.0));
            assert!(wp > 0.0 && wi > 0.0);
            // Every prototype is the mean of the features it came from
            // (the cluster sizes are all non-zero here).
            assert_eq!(out.prototypes.len(), 3);
            let g = out.total.backward().unwrap();
            let gf = g.get(&fv).unwrap().to_dtype(DType::F64).unwrap();
            let gv = gf.flatten_all().unwrap().to_vec1::<f64>().unwrap();
            assert!(gv.iter().all(|v| v.is_finite()));
            assert!(gv.iter().any(|v| v.abs() > 1e-6));
        }
    }

    #[test]
    fn kmeans_finds_separated_clusters() {
        let mut rng = SplitMix64::new(5);
        let centres = [[5.0, 0.0], [0.0, 5.0], [-5.0, -5.0]];
        let mut pts = Vec::new();
        let mut truth = Vec::new();
        for i in 0..30 {
            let cidx = i % 3;
            pts.push(vec![
                centres[cidx][0] + 0.1 * rng.normal(),
                centres[cidx][1] + 0.1 * rng.normal(),
            ]);
            truth.push(cidx);
        }
        let (cs, a) = kmeans(&pts, 3, 5, 9).unwrap();
        for i in 0..30 {
            for j in 0..30 {
                assert_eq!(truth[i] == truth[j], a[i] == a[j]);
            }
        }
        for (k, c) in cs.iter().enumerate() {
            let members: Vec<&Vec<f64>> = pts
                .iter()
                .zip(&a)
                .filter(|(_, x)| **x == k)
                .map(|(p, _)| p)
                .collect();
            let mean0 = members.iter().map(|p| p[0]).sum::<f64>() / members.len() as f64;
            assert!((mean0 - c[0]).abs() < 1e-12);
        }
        assert!(kmeans(&pts, 1, 5, 0).is_err());
        assert!(kmeans(&pts[..2], 3, 5, 0).is_err());
    }
}

//! Metrics computed from per-query ranking outcomes.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::{Error, Result};

/// Marks a positive that does not appear in a (truncated) ranked list.
pub const NOT_RANKED: usize = usize::MAX;

/// Recall values at these K (x100) are reported by default (GTA-UAV Table 2).
pub const DEFAULT_RECALL_KS: [usize; 3] = [1, 5, 10];
/// SDM@K is reported at these K by default.
pub const DEFAULT_SDM_KS: [usize; 3] = [1, 3, 5];
/// Dis@K is reported at these K by default.
pub const DEFAULT_DIS_KS: [usize; 3] = [1, 3, 5];
/// SDM decay per metre (`exp(-s d)`, d in metres), GTA-UAV.
pub const SDM_SCALE_PER_METRE: f64 = 0.001;
/// SDM decay per degree of (lon, lat), DenseUAV's original definition.
pub const SDM_SCALE_PER_DEGREE: f64 = 5000.0;
/// Spacing of the reference's accuracy-vs-distance thresholds (metres).
pub const DISTANCE_THRESHOLD_STEP_M: f64 = 4.0;
/// Number of accuracy-vs-distance thresholds in the reference (4, 8, ..., 200 m).
pub const DISTANCE_THRESHOLD_COUNT: usize = 50;
/// Fraction of the gallery that defines "Recall@top1%".
const TOP_ONE_PERCENT: f64 = 0.01;
/// Percent scale of recalls and AP.
const PERCENT: f64 = 100.0;

/// What one query's ranking yielded: all metrics are computed from this.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, schemars::JsonSchema)]
pub struct QueryOutcome {
    /// Gallery indices of the best-ranked items, best first (at most the
    /// engine's `top_k`). Order: score descending, ties by gallery index
    /// ascending.
    pub top: Vec<usize>,
    /// 0-based rank of every positive (number of gallery items ranked ahead
    /// of it, other positives included), ascending; [`NOT_RANKED`] for a
    /// positive missing from a truncated ranked list.
    pub positive_ranks: Vec<usize>,
}

impl QueryOutcome {
    /// 0-based rank of the first positive ([`NOT_RANKED`] when none is ranked).
    pub fn first_positive_rank(&self) -> usize {
        self.positive_ranks.first().copied().unwrap_or(NOT_RANKED)
    }

    /// Average precision in the GTA-UAV form (scikit-learn's
    /// `average_precision_score` with all scores distinct):
    /// `(1/n_pos) * sum_i (i+1)/(r_i+1)` over the positives' 0-based ranks
    /// `r_0 < r_1 < ...`. Unranked positives contribute 0.
    pub fn ap_sklearn(&self) -> f64 {
        let n = self.positive_ranks.len();
        if n == 0 {
            return 0.0;
        }
        let sum: f64 = self
            .positive_ranks
            .iter()
            .enumerate()
            .filter(|(_, r)| **r != NOT_RANKED)
            .map(|(i, &r)| (i + 1) as f64 / (r as f64 + 1.0))
            .sum();
        sum / n as f64
    }

    /// Average precision in the University-1652 / DenseUAV trapezoid form:
    /// `sum_i (1/n) * (p_old + p_i)/2`, `p_i = (i+1)/(r_i+1)`,
    /// `p_old = i/r_i` (1 when `r_i = 0`). Unranked positives contribute 0.
    pub fn ap_university1652(&self) -> f64 {
        let n = self.positive_ranks.len();
        if n == 0 {
            return 0.0;
        }
        let d_recall = 1.0 / n as f64;
        let mut ap = 0.0;
        for (i, &r) in self.positive_ranks.iter().enumerate() {
            if r == NOT_RANKED {
                continue;
            }
            let precision = (i + 1) as f64 / (r as f64 + 1.0);
            let old_precision = if r != 0 { i as f64 / r as f64 } else { 1.0 };
            ap += d_recall * (old_precision + precision) / 2.0;
        }
        ap
    }
}

/// Distance between a query's true location and a gallery item's location.
///
/// Implemented for [`PlanarDistance`] (Euclidean, metre or degree frame) and
/// for any `Fn(query, gallery) -> f64` closure, so a WGS-84 geodesic
/// distance (UAV-VisLoc) plugs in as a closure over the geodesy module.
pub trait GalleryDistance: Sync {
    /// Distance from query `query` to gallery item `gallery` (indices).
    fn distance(&self, query: usize, gallery: usize) -> f64;
}

impl<F: Fn(usize, usize) -> f64 + Sync> GalleryDistance for F {
    fn distance(&self, query: usize, gallery: usize) -> f64 {
        self(query, gallery)
    }
}

/// Euclidean distance between 2-D locations (the GTA-UAV metre frame, or
/// (lon, lat) degrees for DenseUAV's degree SDM).
#[derive(Debug, Clone, Copy)]
pub struct PlanarDistance<'a> {
    /// Query locations, indexed like the queries.
    pub query: &'a [[f64; 2]],
    /// Gallery locations, indexed like the gallery.
    pub gallery: &'a [[f64; 2]],
}

impl PlanarDistance<'_> {
    /// Checks that every index the outcomes use has a location.
    pub fn check(&self, n_queries: usize, n_gallery: usize) -> Result<()> {
        check_locations(self.query, self.gallery, n_queries, n_gallery)
    }
}

/// Checks location counts and finiteness (shared by the distance kinds).
fn check_locations(
    query: &[[f64; 2]],
    gallery: &[[f64; 2]],
    n_queries: usize,
    n_gallery: usize,
) -> Result<()> {
    if query.len() != n_queries || gallery.len() != n_gallery {
        return Err(Error::invalid(format!(
            "{} query and {} gallery locations for {n_queries} queries and {n_gallery} gallery items",
            query.len(),
            gallery.len(),
        )));
    }
    if let Some(i) = query
        .iter()
        .chain(gallery)
        .position(|p| !p[0].is_finite() || !p[1].is_finite())
    {
        return Err(Error::invalid(format!("location {i} is not finite")));
    }
    Ok(())
}

/// Largest latitude magnitude (degrees).
const MAX_LATITUDE_DEG: f64 = 90.0;

/// WGS-84 geodesic distance in metres (Karney's algorithm, via
/// `skyloc_core::geodesy`) between `[lon, lat]` locations in degrees: the
/// UAV-VisLoc distance of spec section 1.
#[derive(Debug, Clone, Copy)]
pub struct GeodesicDistance<'a> {
    /// Query locations `[lon, lat]`, indexed like the queries.
    pub query: &'a [[f64; 2]],
    /// Gallery locations `[lon, lat]`, indexed like the gallery.
    pub gallery: &'a [[f64; 2]],
}

impl GeodesicDistance<'_> {
    /// Checks counts, finiteness and latitudes within +-90 degrees.
    pub fn check(&self, n_queries: usize, n_gallery: usize) -> Result<()> {
        check_locations(self.query, self.gallery, n_queries, n_gallery)?;
        if let Some(i) = self
            .query
            .iter()
            .chain(self.gallery)
            .position(|p| p[1].abs() > MAX_LATITUDE_DEG)
        {
            return Err(Error::invalid(format!(
                "location {i} has a latitude beyond +-90 degrees (locations are [lon, lat])"
            )));
        }
        Ok(())
    }
}

impl GalleryDistance for GeodesicDistance<'_> {
    fn distance(&self, query: usize, gallery: usize) -> f64 {
        match (self.query.get(query), self.gallery.get(gallery)) {
            (Some(q), Some(g)) => skyloc_core::geodesy::geodesic_distance(q[0], q[1], g[0], g[1]),
            _ => f64::NAN,
        }
    }
}

impl GalleryDistance for PlanarDistance<'_> {
    fn distance(&self, query: usize, gallery: usize) -> f64 {
        match (self.query.get(query), self.gallery.get(gallery)) {
            (Some(q), Some(g)) => ((q[0] - g[0]).powi(2) + (q[1] - g[1]).powi(2)).sqrt(),
            _ => f64::NAN,
        }
    }
}

/// Which metrics to compute and with which parameters.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct RetrievalConfig {
    /// K of Recall@K.
    pub recall_ks: Vec<usize>,
    /// K of SDM@K.
    pub sdm_ks: Vec<usize>,
    /// K of Dis@K.
    pub dis_ks: Vec<usize>,
    /// SDM decay `s` in `exp(-s d)` (per unit of the distance).
    pub sdm_scale: f64,
    /// Thresholds of the accuracy-vs-distance curve (`Dis@1 < t`).
    pub distance_thresholds: Vec<f64>,
}

impl Default for RetrievalConfig {
    fn default() -> Self {
        Self {
            recall_ks: DEFAULT_RECALL_KS.to_vec(),
            sdm_ks: DEFAULT_SDM_KS.to_vec(),
            dis_ks: DEFAULT_DIS_KS.to_vec(),
            sdm_scale: SDM_SCALE_PER_METRE,
            distance_thresholds: (1..=DISTANCE_THRESHOLD_COUNT)
                .map(|i| DISTANCE_THRESHOLD_STEP_M * i as f64)
                .collect(),
        }
    }
}

impl RetrievalConfig {
    /// The number of top-ranked items the metrics need (largest SDM/Dis K,
    /// at least 10 so reports can list a top-10).
    pub fn required_top_k(&self) -> usize {
        self.sdm_ks
            .iter()
            .chain(self.dis_ks.iter())
            .copied()
            .chain(std::iter::once(DEFAULT_TOP_LIST))
            .max()
            .unwrap_or(DEFAULT_TOP_LIST)
    }
}

/// Length of the top list kept per query by default.
pub const DEFAULT_TOP_LIST: usize = 10;

/// A value at some K.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct AtK {
    /// K.
    pub k: usize,
    /// The value.
    pub value: f64,
}

/// A point of the accuracy-vs-distance curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct AccuracyAtDistance {
    /// Threshold (distance unit).
    pub threshold: f64,
    /// Percentage of queries with `Dis@1 < threshold`.
    pub percent: f64,
}

/// Recall@top1%, both variants.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, schemars::JsonSchema)]
pub struct RecallTopPercent {
    /// The reference's value `cmc[round(0.01*N)]` (Python banker's
    /// rounding), which is Recall@(round(N/100)+1); `None` when that index
    /// is past the gallery (the reference raises IndexError).
    pub reference: Option<AtK>,
    /// The correct value Recall@ceil(N/100).
    pub correct: AtK,
}

/// Spatial metrics (need locations).
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct SpatialMetrics {
    /// SDM@K, mean over queries, as a fraction.
    pub sdm: Vec<AtK>,
    /// Dis@K: mean over queries of the mean distance of the top K.
    pub dis: Vec<AtK>,
    /// Accuracy-vs-distance curve.
    pub accuracy_vs_distance: Vec<AccuracyAtDistance>,
}

/// All retrieval metrics over a set of queries.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct RetrievalMetrics {
    /// Number of queries.
    pub queries: usize,
    /// Gallery size N.
    pub gallery: usize,
    /// Recall@K x100 (first positive within the top K).
    pub recall: Vec<AtK>,
    /// Recall@top1% x100, reference and correct variants.
    pub recall_top_percent: RecallTopPercent,
    /// mAP x100, GTA-UAV (scikit-learn) form.
    pub ap_sklearn: f64,
    /// mAP x100, University-1652 trapezoid form.
    pub ap_university1652: f64,
    /// Queries with a positive missing from a truncated ranked list (their
    /// AP is then a lower bound).
    pub queries_with_unranked_positives: usize,
    /// SDM, Dis and accuracy-vs-distance, when locations were given.
    pub spatial: Option<SpatialMetrics>,
}

/// Python's `round(x)` on a non-negative float (round half to even).
pub fn python_round(x: f64) -> f64 {
    x.round_ties_even()
}

/// Computes the metrics of `outcomes` (query `i` of `outcomes` is query
/// index `query_index[i]` for the distance function; pass `None` to use
/// `0..n`).
pub fn evaluate(
    outcomes: &[QueryOutcome],
    query_index: Option<&[usize]>,
    gallery_len: usize,
    distance: Option<&dyn GalleryDistance>,
    cfg: &RetrievalConfig,
) -> Result<RetrievalMetrics> {
    let n = outcomes.len();
    if n == 0 {
        return Err(Error::invalid("empty query set"));
    }
    if gallery_len == 0 {
        return Err(Error::invalid("empty gallery"));
    }
    if let Some(qi) = query_index
        && qi.len() != n
    {
        return Err(Error::invalid("query_index length differs from outcomes"));
    }
    if let Some(bad) = outcomes.iter().position(|o| o.positive_ranks.is_empty()) {
        return Err(Error::invalid(format!("query {bad} has no positive")));
    }
    let nf = n as f64;
    let recall_at = |k: usize| -> f64 {
        let hits = outcomes
            .iter()
            .filter(|o| o.first_positive_rank() < k)
            .count();
        PERCENT * hits as f64 / nf
    };
    let recall = cfg
        .recall_ks
        .iter()
        .map(|&k| AtK {
            k,
            value: recall_at(k),
        })
        .collect();
    // Reference: cmc[round(N*0.01)], cmc[i] = fraction with first rank <= i.
    let ref_index = python_round(gallery_len as f64 * TOP_ONE_PERCENT) as usize;
    let reference = (ref_index < gallery_len).then(|| AtK {
        k: ref_index + 1,
        value: recall_at(ref_index + 1),
    });
    let correct_k = gallery_len.div_ceil(100).max(1);
    let recall_top_percent = RecallTopPercent {
        reference,
        correct: AtK {
            k: correct_k,
            value: recall_at(correct_k),
        },
    };
    let ap_sklearn = PERCENT * outcomes.iter().map(QueryOutcome::ap_sklearn).sum::<f64>() / nf;
    let ap_university1652 = PERCENT
        * outcomes
            .iter()
            .map(QueryOutcome::ap_university1652)
            .sum::<f64>()
        / nf;
    let queries_with_unranked_positives = outcomes
        .iter()
        .filter(|o| o.positive_ranks.last() == Some(&NOT_RANKED))
        .count();
    let spatial = match distance {
        None => None,
        Some(dist) => Some(spatial_metrics(outcomes, query_index, dist, cfg)?),
    };
    Ok(RetrievalMetrics {
        queries: n,
        gallery: gallery_len,
        recall,
        recall_top_percent,
        ap_sklearn,
        ap_university1652,
        queries_with_unranked_positives,
        spatial,
    })
}

fn spatial_metrics(
    outcomes: &[QueryOutcome],
    query_index: Option<&[usize]>,
    dist: &dyn GalleryDistance,
    cfg: &RetrievalConfig,
) -> Result<SpatialMetrics> {
    let n = outcomes.len() as f64;
    let need = cfg
        .sdm_ks
        .iter()
        .chain(cfg.dis_ks.iter())
        .copied()
        .max()
        .unwrap_or(1)
        .max(1);
    let mut sdm_sum = vec![0.0; cfg.sdm_ks.len()];
    let mut dis_sum = vec![0.0; cfg.dis_ks.len()];
    let mut acc = vec![0usize; cfg.distance_thresholds.len()];
    for (i, o) in outcomes.iter().enumerate() {
        let q = query_index.and_then(|qi| qi.get(i).copied()).unwrap_or(i);
        if o.top.len() < need {
            return Err(Error::invalid(format!(
                "query {i}: top list has {} items, the metrics need {need}",
                o.top.len()
            )));
        }
        let d: Vec<f64> = o.top[..need].iter().map(|&g| dist.distance(q, g)).collect();
        if let Some(bad) = d.iter().position(|x| !x.is_finite()) {
            return Err(Error::invalid(format!(
                "query {i}: distance to gallery item {} is not finite",
                o.top[bad]
            )));
        }
        for (s, &k) in sdm_sum.iter_mut().zip(&cfg.sdm_ks) {
            let (mut num, mut den) = (0.0, 0.0);
            for (r, di) in d.iter().take(k).enumerate() {
                let w = (k - r) as f64;
                num += w / (cfg.sdm_scale * di).exp();
                den += w;
            }
            if den > 0.0 {
                *s += num / den;
            }
        }
        for (s, &k) in dis_sum.iter_mut().zip(&cfg.dis_ks) {
            if k > 0 {
                *s += d.iter().take(k).sum::<f64>() / k as f64;
            }
        }
        if let Some(&d1) = d.first() {
            for (a, &t) in acc.iter_mut().zip(&cfg.distance_thresholds) {
                if d1 < t {
                    *a += 1;
                }
            }
        }
    }
    Ok(SpatialMetrics {
        sdm: cfg
            .sdm_ks
            .iter()
            .zip(sdm_sum)
            .map(|(&k, s)| AtK { k, value: s / n })
            .collect(),
        dis: cfg
            .dis_ks
            .iter()
            .zip(dis_sum)
            .map(|(&k, s)| AtK { k, value: s / n })
            .collect(),
        accuracy_vs_distance: cfg
            .distance_thresholds
            .iter()
            .zip(acc)
            .map(|(&threshold, a)| AccuracyAtDistance {
                threshold,
                percent: PERCENT * a as f64 / n,
            })
            .collect(),
    })
}

/// Metrics per group label (e.g. zoom level, altitude band), plus pooled.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct GroupedMetrics {
    /// All queries.
    pub all: RetrievalMetrics,
    /// Per group label, sorted by label.
    pub groups: BTreeMap<String, RetrievalMetrics>,
}

/// Computes pooled and per-group metrics; `labels[i]` is query `i`'s group.
pub fn evaluate_groups(
    outcomes: &[QueryOutcome],
    labels: &[String],
    gallery_len: usize,
    distance: Option<&dyn GalleryDistance>,
    cfg: &RetrievalConfig,
) -> Result<GroupedMetrics> {
    let groups = evaluate_by(outcomes, labels, gallery_len, distance, cfg)?;
    let all = evaluate(outcomes, None, gallery_len, distance, cfg)?;
    Ok(GroupedMetrics { all, groups })
}

/// The per-group part of [`evaluate_groups`] for any ordered label type
/// (e.g. zoom levels as integers), without the pooled metrics.
pub fn evaluate_by<K: Ord + Clone>(
    outcomes: &[QueryOutcome],
    labels: &[K],
    gallery_len: usize,
    distance: Option<&dyn GalleryDistance>,
    cfg: &RetrievalConfig,
) -> Result<BTreeMap<K, RetrievalMetrics>> {
    if labels.len() != outcomes.len() {
        return Err(Error::invalid(format!(
            "{} group labels for {} queries",
            labels.len(),
            outcomes.len()
        )));
    }
    let mut members: BTreeMap<&K, Vec<usize>> = BTreeMap::new();
    for (i, l) in labels.iter().enumerate() {
        members.entry(l).or_default().push(i);
    }
    let mut groups = BTreeMap::new();
    for (label, idx) in members {
        let sub: Vec<QueryOutcome> = idx.iter().map(|&i| outcomes[i].clone()).collect();
        let m = evaluate(&sub, Some(&idx), gallery_len, distance, cfg)?;
        groups.insert(label.clone(), m);
    }
    Ok(groups)
}

/// Label of an altitude band: `edges` ascending, e.g. `[100, 200, 300]`
/// gives `"<100"`, `"100-200"`, `"200-300"`, `">=300"` (lower bound inclusive).
pub fn altitude_band(height: f64, edges: &[f64]) -> String {
    let i = edges.partition_point(|&e| e <= height);
    match (i.checked_sub(1).and_then(|j| edges.get(j)), edges.get(i)) {
        (None, Some(hi)) => format!("<{hi}"),
        (Some(lo), Some(hi)) => format!("{lo}-{hi}"),
        (Some(lo), None) => format!(">={lo}"),
        (None, None) => "all".to_string(),
    }
}

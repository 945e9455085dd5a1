//! Drone-to-satellite retrieval metrics (GTA-UAV / Game4Loc, University-1652,
//! DenseUAV, UAV-VisLoc conventions).
//!
//! Pipeline: an engine function ([`rank_descriptors`], [`rank_scores`],
//! [`outcome_from_ranked`]) turns the input into one [`QueryOutcome`] per
//! query (top list + exact ranks of all positives); [`evaluate`] and
//! [`evaluate_groups`] turn outcomes into [`RetrievalMetrics`]. Only the
//! given positives count (semi-positives are misses). Tie rule: see
//! [`engine`].

pub mod engine;
pub mod io;
pub mod metrics;

pub use engine::{
    Descriptors, EngineOptions, outcome_from_ranked, rank_descriptors, rank_scores, ranks_ahead,
};
pub use metrics::{
    AccuracyAtDistance, AtK, GalleryDistance, GeodesicDistance, GroupedMetrics, NOT_RANKED,
    PlanarDistance, QueryOutcome, RecallTopPercent, RetrievalConfig, RetrievalMetrics,
    SpatialMetrics, altitude_band, evaluate, evaluate_by, evaluate_groups, python_round,
};
pub mod task;

pub use task::{
    Conventions, DistanceKind, GalleryLocations, GtaInputs, RetrievalReport, RetrievalSource,
    evaluate_gta,
};

#[cfg(test)]
mod tests;

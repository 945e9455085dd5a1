//! `manifest.json`: what was built, from what, with which parameters.
//! Its JSON Schema is `docs/schemas/dataset-manifest.schema.json`.

use crate::error::Warning;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// File name of the manifest in the output folder.
pub const MANIFEST_FILE: &str = "manifest.json";
/// File name of the warnings report in the output folder.
pub const WARNINGS_FILE: &str = "warnings.json";
/// Value of [`Manifest::format`].
pub const MANIFEST_FORMAT: &str = "skyloc-dataset";
/// Version of the manifest layout.
pub const MANIFEST_VERSION: u32 = 1;
/// The schema's path in the skyloc repository (recorded in the manifest).
pub const MANIFEST_SCHEMA: &str = "docs/schemas/dataset-manifest.schema.json";

/// An input file and its blake3 hash.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
pub struct InputHash {
    /// The path as given in the input.
    pub path: String,
    /// blake3, hex.
    pub blake3: String,
}

/// Counts per stage.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Counts {
    /// Frames in the input.
    pub frames_in: usize,
    /// Frames skipped (see the warnings).
    pub frames_skipped: usize,
    /// Frames written to the pair files (with at least one tile above the
    /// semi-positive threshold).
    pub frames_paired: usize,
    /// Of those, frames with at least one positive tile (queries).
    pub queries: usize,
    /// Tiles written, by zoom level.
    pub tiles_per_zoom: BTreeMap<u32, usize>,
    /// Tiles not written because they were empty or below the texture
    /// threshold.
    pub tiles_skipped: usize,
    /// Positive pairs.
    pub positive_pairs: usize,
    /// Semi-positive pairs (IoU in the semi range, excluding positives).
    pub semipositive_pairs: usize,
    /// Point clouds written.
    pub clouds: usize,
    /// Depth maps written.
    pub depth_maps: usize,
    /// Records per split file name.
    pub splits: BTreeMap<String, usize>,
}

/// The build manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Always [`MANIFEST_FORMAT`].
    pub format: String,
    /// [`MANIFEST_VERSION`].
    pub version: u32,
    /// The JSON Schema describing this file.
    pub schema: String,
    /// `skyloc-dataset <version>`.
    pub software: String,
    /// The build parameters, as given.
    pub parameters: serde_json::Value,
    /// blake3 of the parameters' JSON.
    pub parameter_hash: String,
    /// Input files and their hashes, sorted by path.
    pub inputs: Vec<InputHash>,
    /// Output files written at the top level of the folder.
    pub outputs: Vec<String>,
    /// Counts per stage.
    pub counts: Counts,
    /// Every warning (frames skipped and why), sorted.
    pub warnings: Vec<Warning>,
}

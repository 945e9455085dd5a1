//! The dataset pipeline: resumable, sharded, deterministic.
//!
//! A build runs in two phases:
//!
//! 1. **Work** (per shard): cut this shard's satellite tiles and process
//!    this shard's frames (footprint, image copy, frustum-cropped cloud,
//!    depth map). Each frame ends with a small record in
//!    `.skyloc/frames/<frame>.json` that names the parameter hash; each
//!    shard's tiles end with `.skyloc/tiles/<i>-of-<n>.json`.
//! 2. **Finish** (once, [`finish`]; `skyloc dataset merge`): read every
//!    record, pair frames with tiles, write the pair files, splits,
//!    `tiles.json`, `warnings.json` and `manifest.json`.
//!
//! An unsharded [`build`] does both. A frame whose record exists with the
//! same parameter hash and whose outputs exist is skipped, so an
//! interrupted build resumes where it stopped. With `--shard i/n` every
//! node of a cluster job array writes disjoint files into the same output
//! folder; after all shards finished, one `skyloc dataset merge` writes the
//! final files (see `docs/DATASET.md`).

pub mod manifest;
mod run;

pub use manifest::{Counts, InputHash, MANIFEST_FILE, Manifest, WARNINGS_FILE};
pub use run::{
    BuildInput, BuildParams, BuildReport, CloudStage, CrossRule, DepthStage, FootprintChoice,
    FrameRecord, Progress, SplitChoice, TileStage, build, finish, work,
};

use crate::{Error, Result};
use std::path::Path;

/// Folder of the per-frame and per-shard state inside an output folder.
pub const STATE_DIR: &str = ".skyloc";

/// One part of a sharded build: frames and tiles with
/// `index % count == shard`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Shard {
    /// This part, `0..count`.
    pub index: usize,
    /// Number of parts.
    pub count: usize,
}

impl Shard {
    /// The whole job.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Parses `"i/n"` (0-based `i < n`).
    pub fn parse(text: &str) -> Result<Self> {
        let bad = || Error::params(format!("shard {text:?} must be i/n with 0 <= i < n"));
        let (i, n) = text.split_once('/').ok_or_else(bad)?;
        let index: usize = i.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }

    /// Whether item number `i` belongs to this shard.
    pub fn owns(&self, i: usize) -> bool {
        i % self.count == self.index
    }
}

/// blake3 of a file's bytes, hex.
pub fn hash_file(path: &Path) -> Result<String> {
    let bytes = skyloc_core::fsutil::read_file(path)?;
    Ok(blake3::hash(&bytes).to_hex().to_string())
}

/// blake3 of a value's JSON serialisation, hex (stable: struct fields in
/// declaration order, maps sorted).
pub fn hash_json<T: serde::Serialize>(value: &T) -> Result<String> {
    let text = serde_json::to_vec(value)
        .map_err(|e| Error::params(format!("cannot serialise parameters: {e}")))?;
    Ok(blake3::hash(&text).to_hex().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_parsing() {
        assert_eq!(Shard::parse("2/5").unwrap(), Shard { index: 2, count: 5 });
        assert!(Shard::parse("5/5").is_err());
        assert!(Shard::parse("1/0").is_err());
        assert!(Shard::parse("x").is_err());
        let s = Shard::parse("1/3").unwrap();
        assert_eq!((0..9).filter(|&i| s.owns(i)).collect::<Vec<_>>(), [1, 4, 7]);
    }

    #[test]
    fn hashes_are_stable() {
        assert_eq!(hash_json(&[1, 2]).unwrap(), hash_json(&[1, 2]).unwrap());
        assert_ne!(hash_json(&[1, 2]).unwrap(), hash_json(&[2, 1]).unwrap());
        // blake3("") is a published test vector.
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("empty");
        std::fs::write(&p, b"").unwrap();
        assert_eq!(
            hash_file(&p).unwrap(),
            "af1349b9f5f9a1a6a0404dea36dcc9499bcb25c9adc112b7cc9a93cae41f3262"
        );
    }
}

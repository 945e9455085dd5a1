//! The layout of a dataset folder, in one place: every crate that reads or
//! writes a dataset (the builder, the retrieval training and evaluation,
//! the localiser's map, the report) goes through these names.
//!
//! ```text
//! DATASET/
//!   drone/images/   drone frames            (DRONE_IMAGES)
//!   drone/lidar/    frustum-cropped clouds  (DRONE_LIDAR)
//!   drone/depth/    splatted depth maps     (DRONE_DEPTH)
//!   satellite/      tiles                   (SATELLITE_DIR)
//!   tiles.json      the tile index          (TILES_JSON)
//!   {same|cross}-area-drone2sate-{train|test}.json   pair files
//!   manifest.json, warnings.json, .skyloc/  the build's record and state
//! ```

use std::path::{Path, PathBuf};

/// Drone frames.
pub const DRONE_IMAGES: &str = "drone/images";
/// Frustum-cropped point clouds of the drone frames.
pub const DRONE_LIDAR: &str = "drone/lidar";
/// Splatted depth maps of the drone frames.
pub const DRONE_DEPTH: &str = "drone/depth";
/// Satellite tiles.
pub const SATELLITE_DIR: &str = "satellite";
/// The tile index.
pub const TILES_JSON: &str = "tiles.json";
/// Same-area training pairs.
pub const SAME_TRAIN_JSON: &str = "same-area-drone2sate-train.json";
/// Same-area test pairs.
pub const SAME_TEST_JSON: &str = "same-area-drone2sate-test.json";
/// Cross-area training pairs.
pub const CROSS_TRAIN_JSON: &str = "cross-area-drone2sate-train.json";
/// Cross-area test pairs.
pub const CROSS_TEST_JSON: &str = "cross-area-drone2sate-test.json";

/// Which area rule a pair file's split follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Area {
    /// Train and test frames over the same area (`same-area-...`).
    Same,
    /// Train and test areas disjoint (`cross-area-...`).
    Cross,
}

impl Area {
    /// The file-name prefix: `"same"` or `"cross"`.
    pub fn prefix(self) -> &'static str {
        match self {
            Self::Same => "same",
            Self::Cross => "cross",
        }
    }
}

/// The train or the test half of a split.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Half {
    /// `...-train.json`.
    Train,
    /// `...-test.json`.
    Test,
}

impl Half {
    /// `"train"` or `"test"`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Train => "train",
            Self::Test => "test",
        }
    }
}

/// The pair file name of `area` and `half`, e.g.
/// `cross-area-drone2sate-test.json` (GTA-UAV's names).
pub fn pairs_json(area: Area, half: Half) -> &'static str {
    match (area, half) {
        (Area::Same, Half::Train) => SAME_TRAIN_JSON,
        (Area::Same, Half::Test) => SAME_TEST_JSON,
        (Area::Cross, Half::Train) => CROSS_TRAIN_JSON,
        (Area::Cross, Half::Test) => CROSS_TEST_JSON,
    }
}

/// A dataset folder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DatasetDir {
    /// The folder.
    pub root: PathBuf,
}

impl DatasetDir {
    /// The dataset at `root`.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    /// Its tile index.
    pub fn tiles_json(&self) -> PathBuf {
        self.root.join(TILES_JSON)
    }

    /// Its tile folder.
    pub fn satellite_dir(&self) -> PathBuf {
        self.root.join(SATELLITE_DIR)
    }

    /// The file of tile `name` (as the tile index names it).
    pub fn tile(&self, name: &str) -> PathBuf {
        self.satellite_dir().join(name)
    }

    /// Its drone frame folder.
    pub fn drone_images(&self) -> PathBuf {
        self.root.join(DRONE_IMAGES)
    }

    /// A pair file.
    pub fn pairs_json(&self, area: Area, half: Half) -> PathBuf {
        self.root.join(pairs_json(area, half))
    }

    /// The folder itself.
    pub fn path(&self) -> &Path {
        &self.root
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_gta_uavs() {
        for area in [Area::Same, Area::Cross] {
            for half in [Half::Train, Half::Test] {
                let want = format!("{}-area-drone2sate-{}.json", area.prefix(), half.name());
                assert_eq!(pairs_json(area, half), want);
            }
        }
        let d = DatasetDir::new("/data/set");
        assert_eq!(d.tiles_json(), Path::new("/data/set/tiles.json"));
        assert_eq!(
            d.tile("5_0_1_2.png"),
            Path::new("/data/set/satellite/5_0_1_2.png")
        );
        assert_eq!(d.drone_images(), Path::new("/data/set/drone/images"));
        assert_eq!(
            d.pairs_json(Area::Cross, Half::Train),
            Path::new("/data/set/cross-area-drone2sate-train.json")
        );
    }
}

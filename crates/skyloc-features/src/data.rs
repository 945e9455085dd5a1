//! Retrieval data from a dataset folder written by skyloc-dataset (the
//! GTA-UAV / Game4Loc layout): drone frames, satellite tiles and the pair
//! JSONs.
//!
//! Every image is preprocessed once ([`crate::retrieve::preprocess`]:
//! shorter side to `size`, centre crop, ImageNet normalisation) and kept in
//! memory as `[3, size, size]` planes. The gallery is every written tile
//! of `tiles.json` (all zoom levels, in its order): a stricter protocol
//! than a gallery restricted to the test area.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rayon::prelude::*;
use skyloc_nn::Normalisation;

use crate::retrieve::{RgbImage, preprocess};
use crate::{Error, Result};

/// The dataset layout's names (owned by `skyloc_dataset::layout`).
pub use skyloc_dataset::layout::{
    CROSS_TEST_JSON, CROSS_TRAIN_JSON, SAME_TEST_JSON, SAME_TRAIN_JSON, SATELLITE_DIR, TILES_JSON,
};

/// Preprocessed images, `[n, 3, size, size]` row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageStack {
    /// Side of every image.
    pub size: usize,
    /// Number of images.
    pub len: usize,
    /// `len * 3 * size * size` values.
    pub data: Vec<f32>,
}

impl ImageStack {
    /// Values per image.
    pub fn stride(&self) -> usize {
        3 * self.size * self.size
    }

    /// Image `i`.
    pub fn image(&self, i: usize) -> &[f32] {
        &self.data[i * self.stride()..(i + 1) * self.stride()]
    }
}

/// One drone query of a split.
#[derive(Debug, Clone, PartialEq)]
pub struct Query {
    /// Drone image file name.
    pub name: String,
    /// Positive tiles: (gallery index, IoU).
    pub positives: Vec<(usize, f64)>,
    /// Positive and semi-positive tiles (gallery indices).
    pub linked: Vec<usize>,
}

/// One split: its queries and their images.
#[derive(Debug, Clone, PartialEq)]
pub struct Split {
    /// The pair JSON it was read from.
    pub pairs_json: PathBuf,
    /// Queries in file order.
    pub queries: Vec<Query>,
    /// Their preprocessed images, same order.
    pub images: ImageStack,
    /// Their image files, same order.
    pub paths: Vec<PathBuf>,
}

/// A dataset in memory.
#[derive(Debug, Clone, PartialEq)]
pub struct RetrievalData {
    /// Dataset folder.
    pub root: PathBuf,
    /// Gallery tile names (`tiles.json` order).
    pub tiles: Vec<String>,
    /// Their centres in the loc frame (the frame of `drone_loc_x_y`).
    pub tile_locations: Vec<[f64; 2]>,
    /// Their preprocessed images.
    pub tile_images: ImageStack,
    /// Training split.
    pub train: Split,
    /// Test split.
    pub test: Split,
}

/// Reads and preprocesses one image file.
pub fn load_image(path: &Path, size: usize, norm: &Normalisation) -> Result<Vec<f32>> {
    let img = image::open(path).map_err(|e| Error::image(path, format!("cannot decode: {e}")))?;
    let rgb = img.to_rgb8();
    let (w, h) = (rgb.width() as usize, rgb.height() as usize);
    if w < size / 4 || h < size / 4 {
        return Err(Error::image(
            path,
            format!("{w}x{h} is too small for {size}x{size} inputs"),
        ));
    }
    let t = preprocess(
        &RgbImage {
            width: w,
            height: h,
            data: rgb.as_raw(),
        },
        size,
        norm,
    )?;
    Ok(t.data)
}

/// Loads `paths` in parallel (results in input order).
pub fn load_stack(paths: &[PathBuf], size: usize, norm: &Normalisation) -> Result<ImageStack> {
    let parts: Vec<Vec<f32>> = paths
        .par_iter()
        .map(|p| load_image(p, size, norm))
        .collect::<Result<_>>()?;
    Ok(ImageStack {
        size,
        len: parts.len(),
        data: parts.concat(),
    })
}

fn read_split(
    root: &Path,
    json: &Path,
    tile_index: &BTreeMap<&str, usize>,
    size: usize,
    norm: &Normalisation,
) -> Result<Split> {
    let records = skyloc_dataset::gta::read_pairs(json)?;
    let mut queries = Vec::with_capacity(records.len());
    let mut paths = Vec::with_capacity(records.len());
    for r in &records {
        let find = |t: &String| {
            tile_index.get(t.as_str()).copied().ok_or_else(|| {
                Error::image(
                    json,
                    format!(
                        "{}: tile {t} is not in {}",
                        r.drone_img_name,
                        root.join(SATELLITE_DIR).display()
                    ),
                )
            })
        };
        let positives = r
            .pair_pos_sate_img_list
            .iter()
            .zip(&r.pair_pos_sate_weight_list)
            .map(|(t, w)| Ok((find(t)?, *w)))
            .collect::<Result<Vec<_>>>()?;
        let linked = r
            .pair_pos_semipos_sate_img_list
            .iter()
            .map(find)
            .collect::<Result<Vec<_>>>()?;
        paths.push(root.join(&r.drone_img_dir).join(&r.drone_img_name));
        queries.push(Query {
            name: r.drone_img_name.clone(),
            positives,
            linked,
        });
    }
    Ok(Split {
        pairs_json: json.to_path_buf(),
        queries,
        images: load_stack(&paths, size, norm)?,
        paths,
    })
}

impl RetrievalData {
    /// Loads the cross-area splits of the dataset at `root` with images of
    /// side `size`, normalised with `norm`.
    pub fn load(root: &Path, size: usize, norm: &Normalisation) -> Result<Self> {
        Self::load_splits(
            root,
            &root.join(CROSS_TRAIN_JSON),
            &root.join(CROSS_TEST_JSON),
            size,
            norm,
        )
    }

    /// Loads the given train and test pair JSONs.
    pub fn load_splits(
        root: &Path,
        train_json: &Path,
        test_json: &Path,
        size: usize,
        norm: &Normalisation,
    ) -> Result<Self> {
        let mut data = Self::load_gallery(root, size, norm)?;
        data.train = data.read_split(train_json, norm)?;
        data.test = data.read_split(test_json, norm)?;
        Ok(data)
    }

    /// Loads the gallery only (tiles.json and the tiles); `train` and
    /// `test` are empty, for [`read_split`](Self::read_split).
    pub fn load_gallery(root: &Path, size: usize, norm: &Normalisation) -> Result<Self> {
        let dir = root.join(SATELLITE_DIR);
        let index_path = root.join(TILES_JSON);
        let tile_index = skyloc_dataset::tiles::TileIndex::read_json(&index_path)?;
        if tile_index.tiles.is_empty() {
            return Err(Error::image(index_path, "the gallery has no tiles"));
        }
        let tiles: Vec<String> = tile_index.tiles.iter().map(|t| t.name.clone()).collect();
        let tile_locations = tile_index.tiles.iter().map(|t| t.center_loc).collect();
        let paths: Vec<PathBuf> = tiles.iter().map(|t| dir.join(t)).collect();
        let tile_images = load_stack(&paths, size, norm)?;
        let empty = || Split {
            pairs_json: PathBuf::new(),
            queries: Vec::new(),
            images: ImageStack {
                size,
                len: 0,
                data: Vec::new(),
            },
            paths: Vec::new(),
        };
        Ok(Self {
            root: root.to_path_buf(),
            tiles,
            tile_locations,
            tile_images,
            train: empty(),
            test: empty(),
        })
    }

    /// Reads one more split (a pair JSON over this gallery, e.g. the
    /// same-area test file), its images preprocessed like the gallery's.
    pub fn read_split(&self, json: &Path, norm: &Normalisation) -> Result<Split> {
        let index: BTreeMap<&str, usize> = self
            .tiles
            .iter()
            .enumerate()
            .map(|(i, n)| (n.as_str(), i))
            .collect();
        read_split(&self.root, json, &index, self.tile_images.size, norm)
    }
}

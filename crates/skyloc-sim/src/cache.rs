//! A tile cache in front of any [`Scene`]: the scene is sampled once per
//! tile at its native GSD (with a box-filtered mip pyramid), and windows
//! are resampled from the cached tiles. Procedural scenes are expensive to
//! evaluate (tens of noise lookups per pixel); a flight that views the same
//! ground many times, or a renderer that needs windows at many GSDs, pays
//! for each ground pixel once.
//!
//! The cache holds at most [`CacheParams::max_bytes`] of tiles (least
//! recently used tiles are dropped). Results do not depend on what is
//! cached: a tile is a deterministic function of the scene, so a window is
//! the same whether its tiles were generated now or earlier.
//!
//! Sampling rule: a window at GSD `s` reads mip level
//! `l = floor(log2(s / native))` (level 0 for finer windows), colour and
//! elevation bilinear at the window's pixel centres, labels from the nearest
//! cell. At `s = native` on the native grid the window equals the scene's
//! own window exactly.

use crate::scene::{LandCover, MAX_WINDOW_PIXELS, Scene, SceneInfo, SceneWindow};
use crate::{Error, Result};
use rayon::prelude::*;
use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// Default tile side at the native GSD, pixels.
pub const DEFAULT_TILE_PX: usize = 256;
/// Default memory budget of the cache, bytes (768 MiB).
pub const DEFAULT_MAX_BYTES: usize = 768 << 20;
/// Mip levels kept per tile (level `l` has GSD `native * 2^l`).
pub const DEFAULT_LEVELS: usize = 6;

/// Cache parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CacheParams {
    /// Tile side at the native GSD, pixels (a multiple of `2^(levels-1)`).
    pub tile_px: usize,
    /// Memory budget, bytes.
    pub max_bytes: usize,
    /// Mip levels per tile.
    pub levels: usize,
}

impl Default for CacheParams {
    fn default() -> Self {
        Self {
            tile_px: DEFAULT_TILE_PX,
            max_bytes: DEFAULT_MAX_BYTES,
            levels: DEFAULT_LEVELS,
        }
    }
}

/// One mip level of a tile.
#[derive(Debug)]
struct Level {
    side: usize,
    rgb: Vec<[f32; 3]>,
    z: Vec<f32>,
    labels: Vec<u8>,
}

impl Level {
    fn bytes(&self) -> usize {
        self.rgb.len() * 12 + self.z.len() * 4 + self.labels.len()
    }

    /// The 2 x 2 box-filtered half-resolution level (elevation: mean of the
    /// finite cells; label: the top-left cell's).
    fn half(&self) -> Level {
        let side = self.side / 2;
        let mut out = Level {
            side,
            rgb: Vec::with_capacity(side * side),
            z: Vec::with_capacity(side * side),
            labels: Vec::with_capacity(side * side),
        };
        for r in 0..side {
            for c in 0..side {
                let idx = [
                    2 * r * self.side + 2 * c,
                    2 * r * self.side + 2 * c + 1,
                    (2 * r + 1) * self.side + 2 * c,
                    (2 * r + 1) * self.side + 2 * c + 1,
                ];
                let mut rgb = [0f32; 3];
                let (mut zs, mut nz) = (0f32, 0u32);
                for &i in &idx {
                    if let Some(p) = self.rgb.get(i) {
                        for k in 0..3 {
                            rgb[k] += 0.25 * p[k];
                        }
                    }
                    if let Some(&z) = self.z.get(i)
                        && z.is_finite()
                    {
                        zs += z;
                        nz += 1;
                    }
                }
                out.rgb.push(rgb);
                out.z.push(if nz > 0 { zs / nz as f32 } else { f32::NAN });
                out.labels
                    .push(self.labels.get(idx[0]).copied().unwrap_or(0));
            }
        }
        out
    }
}

#[derive(Debug)]
struct Tile {
    levels: Vec<Level>,
}

#[derive(Debug, Default)]
struct Store {
    tiles: HashMap<(i64, i64), (Arc<Tile>, u64)>,
    bytes: usize,
    clock: u64,
}

/// A [`Scene`] that caches another scene's tiles (see the module docs).
pub struct CachedScene<'a> {
    inner: &'a dyn Scene,
    info: SceneInfo,
    params: CacheParams,
    /// Map coordinates of the native grid's top-left corner.
    origin: [f64; 2],
    store: Mutex<Store>,
}

impl std::fmt::Debug for CachedScene<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CachedScene")
            .field("inner", &self.inner)
            .field("params", &self.params)
            .finish_non_exhaustive()
    }
}

impl<'a> CachedScene<'a> {
    /// A cache in front of `inner`.
    pub fn new(inner: &'a dyn Scene, params: CacheParams) -> Result<Self> {
        let info = inner.info().clone();
        let step = 1usize << params.levels.saturating_sub(1);
        if params.levels == 0 || params.tile_px == 0 || !params.tile_px.is_multiple_of(step) {
            return Err(Error::params(format!(
                "cache tile side {} must be a positive multiple of 2^(levels - 1) = {step}",
                params.tile_px
            )));
        }
        let g = info.gsd;
        let origin = [(info.min[0] / g).floor() * g, (info.max[1] / g).ceil() * g];
        Ok(Self {
            inner,
            info,
            params,
            origin,
            store: Mutex::new(Store::default()),
        })
    }

    /// Bytes of tiles held now.
    pub fn cached_bytes(&self) -> usize {
        self.store.lock().map_or(0, |s| s.bytes)
    }

    fn tile_m(&self) -> f64 {
        self.info.gsd * self.params.tile_px as f64
    }

    fn make_tile(&self, key: (i64, i64)) -> Result<Tile> {
        let g = self.info.gsd;
        let t = self.tile_m();
        let x0 = self.origin[0] + key.0 as f64 * t;
        let y1 = self.origin[1] - key.1 as f64 * t;
        let half = 0.5 * g;
        let w = self
            .inner
            .window([x0 + half, y1 - t + half], [x0 + t - half, y1 - half], g)?;
        let side = self.params.tile_px;
        if w.width != side || w.height != side {
            return Err(Error::Scene(format!(
                "scene returned a {} x {} window for a {side} px cache tile",
                w.width, w.height
            )));
        }
        let n = side * side;
        let mut level = Level {
            side,
            rgb: w
                .rgb
                .iter()
                .map(|p| [f32::from(p[0]), f32::from(p[1]), f32::from(p[2])])
                .collect(),
            z: w.elevation,
            labels: w
                .labels
                .unwrap_or_else(|| vec![LandCover::Unknown as u8; n]),
        };
        let mut levels = Vec::with_capacity(self.params.levels);
        for _ in 1..self.params.levels {
            let next = level.half();
            levels.push(level);
            level = next;
        }
        levels.push(level);
        Ok(Tile { levels })
    }

    /// The tiles covering level-0 cells `[c0, c1] x [r0, r1]`, generating
    /// the missing ones in parallel.
    fn tiles(&self, c0: i64, c1: i64, r0: i64, r1: i64) -> Result<HashMap<(i64, i64), Arc<Tile>>> {
        let t = self.params.tile_px as i64;
        let keys: Vec<(i64, i64)> = (r0.div_euclid(t)..=r1.div_euclid(t))
            .flat_map(|ty| (c0.div_euclid(t)..=c1.div_euclid(t)).map(move |tx| (tx, ty)))
            .collect();
        let mut have = HashMap::new();
        let missing: Vec<(i64, i64)> = {
            let mut store = self
                .store
                .lock()
                .map_err(|_| Error::Scene("scene cache poisoned".into()))?;
            store.clock += 1;
            let now = store.clock;
            let mut missing = Vec::new();
            for k in &keys {
                if let Some((tile, used)) = store.tiles.get_mut(k) {
                    *used = now;
                    have.insert(*k, Arc::clone(tile));
                } else {
                    missing.push(*k);
                }
            }
            missing
        };
        let made: Vec<((i64, i64), Arc<Tile>)> = missing
            .par_iter()
            .map(|&k| self.make_tile(k).map(|tile| (k, Arc::new(tile))))
            .collect::<Result<_>>()?;
        let mut store = self
            .store
            .lock()
            .map_err(|_| Error::Scene("scene cache poisoned".into()))?;
        let now = store.clock;
        for (k, tile) in made {
            let bytes: usize = tile.levels.iter().map(Level::bytes).sum();
            if store.tiles.insert(k, (Arc::clone(&tile), now)).is_none() {
                store.bytes += bytes;
            }
            have.insert(k, tile);
        }
        // Evict the least recently used tiles beyond the budget (never the
        // ones this request holds: they stay alive through `have`).
        while store.bytes > self.params.max_bytes {
            let Some(oldest) = store
                .tiles
                .iter()
                .filter(|(k, _)| !have.contains_key(k))
                .min_by_key(|(k, (_, used))| (*used, **k))
                .map(|(k, _)| *k)
            else {
                break;
            };
            if let Some((tile, _)) = store.tiles.remove(&oldest) {
                let bytes: usize = tile.levels.iter().map(Level::bytes).sum();
                store.bytes = store.bytes.saturating_sub(bytes);
            }
        }
        Ok(have)
    }
}

/// Reads cells of one mip level across tiles.
struct LevelView<'t> {
    tiles: &'t HashMap<(i64, i64), Arc<Tile>>,
    level: usize,
    side: i64,
}

impl LevelView<'_> {
    fn cell(&self, col: i64, row: i64) -> Option<(&Level, usize)> {
        let key = (col.div_euclid(self.side), row.div_euclid(self.side));
        let tile = self.tiles.get(&key)?;
        let lv = tile.levels.get(self.level)?;
        let (c, r) = (col.rem_euclid(self.side), row.rem_euclid(self.side));
        Some((lv, (r * self.side + c) as usize))
    }
}

impl Scene for CachedScene<'_> {
    fn info(&self) -> &SceneInfo {
        &self.info
    }

    fn window(&self, min: [f64; 2], max: [f64; 2], gsd: f64) -> Result<SceneWindow> {
        let (origin, width, height) = SceneWindow::grid(min, max, gsd, MAX_WINDOW_PIXELS)?;
        let g = self.info.gsd;
        let ratio = (gsd / g).max(1.0);
        let level = (ratio.log2().floor() as usize).min(self.params.levels - 1);
        let gl = g * (1u64 << level) as f64;
        let side = (self.params.tile_px >> level) as i64;
        // Level-0 cells covering the window (+1 for bilinear neighbours).
        let scale0 = |x: f64, y: f64| {
            (
                ((x - self.origin[0]) / g).floor() as i64,
                ((self.origin[1] - y) / g).floor() as i64,
            )
        };
        let (c0, r0) = scale0(origin[0], origin[1]);
        let (c1, r1) = scale0(
            origin[0] + width as f64 * gsd,
            origin[1] - height as f64 * gsd,
        );
        let pad = 1i64 << (level + 1);
        let tiles = self.tiles(c0 - pad, c1 + pad, r0 - pad, r1 + pad)?;
        let view = LevelView {
            tiles: &tiles,
            level,
            side,
        };
        let n = width * height;
        let mut rgb = vec![[0u8; 3]; n];
        let mut elevation = vec![f32::NAN; n];
        let mut labels = vec![LandCover::Unknown as u8; n];
        let info = &self.info;
        if width > 0 {
            rgb.par_chunks_mut(width)
                .zip(elevation.par_chunks_mut(width))
                .zip(labels.par_chunks_mut(width))
                .enumerate()
                .for_each(|(row, ((rgb_row, z_row), l_row))| {
                    let y = origin[1] - (row as f64 + 0.5) * gsd;
                    let v = (self.origin[1] - y) / gl - 0.5;
                    let rv = v.floor();
                    let fv = (v - rv) as f32;
                    let rv = rv as i64;
                    for (col, ((c, z), l)) in rgb_row
                        .iter_mut()
                        .zip(z_row.iter_mut())
                        .zip(l_row.iter_mut())
                        .enumerate()
                    {
                        let x = origin[0] + (col as f64 + 0.5) * gsd;
                        if !info.contains(x, y) {
                            continue;
                        }
                        let u = (x - self.origin[0]) / gl - 0.5;
                        let cu = u.floor();
                        let fu = (u - cu) as f32;
                        let cu = cu as i64;
                        let corners = [
                            (cu, rv, (1.0 - fu) * (1.0 - fv)),
                            (cu + 1, rv, fu * (1.0 - fv)),
                            (cu, rv + 1, (1.0 - fu) * fv),
                            (cu + 1, rv + 1, fu * fv),
                        ];
                        let mut acc = [0f32; 3];
                        let mut zacc = 0f32;
                        let mut ok = true;
                        for (cc, rr, w) in corners {
                            match view.cell(cc, rr) {
                                Some((lv, i)) => {
                                    if let (Some(p), Some(&zz)) = (lv.rgb.get(i), lv.z.get(i)) {
                                        for k in 0..3 {
                                            acc[k] += w * p[k];
                                        }
                                        zacc += w * zz;
                                    } else {
                                        ok = false;
                                    }
                                }
                                None => ok = false,
                            }
                        }
                        if !ok {
                            continue;
                        }
                        *c = [
                            acc[0].round().clamp(0.0, 255.0) as u8,
                            acc[1].round().clamp(0.0, 255.0) as u8,
                            acc[2].round().clamp(0.0, 255.0) as u8,
                        ];
                        *z = zacc;
                        let (nc, nr) = (u.round() as i64, v.round() as i64);
                        if let Some((lv, i)) = view.cell(nc, nr) {
                            *l = lv.labels.get(i).copied().unwrap_or(0);
                        }
                    }
                });
        }
        Ok(SceneWindow {
            origin,
            gsd,
            width,
            height,
            rgb,
            elevation,
            labels: self.info.has_labels.then_some(labels),
        })
    }

    fn height_at(&self, x: f64, y: f64) -> Option<f64> {
        self.inner.height_at(x, y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::procedural::{ProceduralParams, ProceduralScene};

    fn scene() -> ProceduralScene {
        ProceduralScene::new(ProceduralParams {
            seed: 4,
            size_m: [300.0, 300.0],
            gsd: 1.0,
            ..ProceduralParams::default()
        })
        .unwrap()
    }

    #[test]
    fn native_windows_equal_the_scene_and_caching_is_invisible() {
        let s = scene();
        let params = CacheParams {
            tile_px: 64,
            levels: 3,
            ..CacheParams::default()
        };
        let cached = CachedScene::new(&s, params).unwrap();
        let (min, max) = ([40.2, 70.9], [130.4, 120.1]);
        let direct = s.window(min, max, 1.0).unwrap();
        let a = cached.window(min, max, 1.0).unwrap();
        assert_eq!(a.rgb, direct.rgb);
        assert_eq!(a.labels, direct.labels);
        for (x, y) in a.elevation.iter().zip(&direct.elevation) {
            assert!(x == y || (x.is_nan() && y.is_nan()), "{x} {y}");
        }
        // A tiny budget (evicting everything) gives the same bytes.
        let tiny = CachedScene::new(
            &s,
            CacheParams {
                max_bytes: 1,
                ..params
            },
        )
        .unwrap();
        for gsd in [0.5, 1.0, 2.7, 5.0] {
            let x = cached.window(min, max, gsd).unwrap();
            let y = tiny.window(min, max, gsd).unwrap();
            assert_eq!(x.rgb, y.rgb);
        }
        // A coarse window is close to the scene's own coarse sampling.
        let coarse = cached.window(min, max, 2.0).unwrap();
        let exact = s.window(min, max, 2.0).unwrap();
        let n = coarse.elevation.len() as f64;
        let mean_dz = coarse
            .elevation
            .iter()
            .zip(&exact.elevation)
            .filter(|(a, b)| a.is_finite() && b.is_finite())
            .map(|(a, b)| f64::from((a - b).abs()))
            .sum::<f64>()
            / n;
        assert!(mean_dz < 1.5, "mean |dz| {mean_dz}");
        assert!(
            CachedScene::new(
                &s,
                CacheParams {
                    tile_px: 30,
                    ..params
                }
            )
            .is_err()
        );
    }
}

//! The spatial index of a tile set: a uniform grid over tile bounds per
//! zoom level, which the IoU pairing queries for a footprint's candidates.

use super::TileRecord;

/// A uniform grid over tile bounds, one grid per zoom level: each tile is
/// listed in every cell its bounds overlap.
#[derive(Debug, Clone, Default)]
pub(crate) struct SpatialGrid {
    levels: Vec<GridLevel>,
}

#[derive(Debug, Clone)]
struct GridLevel {
    zoom: u32,
    origin: [f64; 2],
    cell: [f64; 2],
    dims: [usize; 2],
    /// Tile positions per cell, row-major (cells `dims[0]` wide).
    cells: Vec<Vec<u32>>,
}

/// Cells per level at most (memory guard).
const MAX_GRID_CELLS: usize = 1 << 22;

impl SpatialGrid {
    /// Build over the tiles (any order).
    pub(crate) fn build(tiles: &[TileRecord]) -> Self {
        let mut zooms: Vec<u32> = tiles.iter().map(|t| t.zoom).collect();
        zooms.sort_unstable();
        zooms.dedup();
        let mut levels = Vec::with_capacity(zooms.len());
        for z in zooms {
            let members: Vec<usize> = (0..tiles.len()).filter(|&i| tiles[i].zoom == z).collect();
            let mut min = [f64::INFINITY; 2];
            let mut max = [f64::NEG_INFINITY; 2];
            let mut size = [0.0f64; 2];
            for &i in &members {
                let b = tiles[i].bounds;
                for k in 0..2 {
                    min[k] = min[k].min(b[0][k]);
                    max[k] = max[k].max(b[1][k]);
                    size[k] = size[k].max(b[1][k] - b[0][k]);
                }
            }
            let n = members.len().max(1) as f64;
            let mut cell = [0.0; 2];
            let mut dims = [1usize; 2];
            for k in 0..2 {
                let extent = (max[k] - min[k]).max(f64::MIN_POSITIVE);
                // About one tile per cell, bounded by the memory guard.
                let c = if size[k] > 0.0 { size[k] } else { extent };
                let d = ((extent / c).ceil() as usize)
                    .clamp(1, (MAX_GRID_CELLS as f64).sqrt() as usize);
                dims[k] = d.min(n as usize * 4 + 1);
                cell[k] = extent / dims[k] as f64;
            }
            let mut cells = vec![Vec::new(); dims[0] * dims[1]];
            let lv = GridLevel {
                zoom: z,
                origin: min,
                cell,
                dims,
                cells: Vec::new(),
            };
            for &i in &members {
                let b = tiles[i].bounds;
                let (c0, c1) = lv.range(b[0][0], b[1][0], 0);
                let (r0, r1) = lv.range(b[0][1], b[1][1], 1);
                for r in r0..=r1 {
                    for c in c0..=c1 {
                        cells[r * dims[0] + c].push(i as u32);
                    }
                }
            }
            levels.push(GridLevel { cells, ..lv });
        }
        Self { levels }
    }

    /// Tiles of `zoom` whose bounds intersect `[min, max]`, ascending.
    pub(crate) fn query(
        &self,
        tiles: &[TileRecord],
        zoom: u32,
        min: [f64; 2],
        max: [f64; 2],
        out: &mut Vec<usize>,
    ) {
        out.clear();
        let Some(lv) = self.levels.iter().find(|l| l.zoom == zoom) else {
            return;
        };
        let end = [
            lv.origin[0] + lv.cell[0] * lv.dims[0] as f64,
            lv.origin[1] + lv.cell[1] * lv.dims[1] as f64,
        ];
        if max[0] < lv.origin[0] || max[1] < lv.origin[1] || min[0] > end[0] || min[1] > end[1] {
            return;
        }
        let (c0, c1) = lv.range(min[0], max[0], 0);
        let (r0, r1) = lv.range(min[1], max[1], 1);
        for r in r0..=r1 {
            for c in c0..=c1 {
                if let Some(cell) = lv.cells.get(r * lv.dims[0] + c) {
                    for &i in cell {
                        let i = i as usize;
                        let Some(t) = tiles.get(i) else { continue };
                        let b = t.bounds;
                        if b[0][0] <= max[0]
                            && b[1][0] >= min[0]
                            && b[0][1] <= max[1]
                            && b[1][1] >= min[1]
                        {
                            out.push(i);
                        }
                    }
                }
            }
        }
        out.sort_unstable();
        out.dedup();
    }
}

impl GridLevel {
    fn range(&self, lo: f64, hi: f64, k: usize) -> (usize, usize) {
        let last = self.dims[k] - 1;
        let f = |v: f64| {
            let c = ((v - self.origin[k]) / self.cell[k]).floor();
            if c.is_nan() || c < 0.0 {
                0
            } else {
                (c as usize).min(last)
            }
        };
        (f(lo), f(hi))
    }
}

//! Writing scenes and flights to disk: the map of a scene as GeoTIFF
//! mosaics ([`export_map`]) and whole flight folders
//! (`docs/FLIGHT_FORMAT.md`).
//!
//! Maps are written tile by tile, so a scene of any size is exported in
//! bounded memory (one tile of colour, elevation and labels at a time).

use crate::scene::{LandCover, Scene, SceneWindow};
use crate::{Error, Result};
use skyloc_core::raster::{Raster, geotiff};
use std::path::Path;

/// Default side of one exported map tile, pixels.
pub const DEFAULT_MAP_TILE_PX: usize = 2048;
/// Sub-folders of a flight folder's map.
const ORTHO_DIR: &str = "map/ortho";
const DSM_DIR: &str = "map/dsm";
const LABELS_DIR: &str = "map/labels";

/// How to export a scene's map.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct MapExportParams {
    /// Pixel size of the exported rasters, metres (`None`: the scene's
    /// native GSD).
    pub gsd: Option<f64>,
    /// Side of one GeoTIFF tile, pixels.
    pub tile_px: usize,
}

impl Default for MapExportParams {
    fn default() -> Self {
        Self {
            gsd: None,
            tile_px: DEFAULT_MAP_TILE_PX,
        }
    }
}

/// The files [`export_map`] wrote, relative to the flight folder, in
/// row-major tile order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MapFiles {
    /// Ortho RGB tiles.
    pub ortho: Vec<String>,
    /// DSM tiles (float32 metres, NaN = no data).
    pub dsm: Vec<String>,
    /// Land-cover tiles (u8), when the scene has labels.
    pub labels: Vec<String>,
    /// Pixel size used.
    pub gsd: f64,
    /// Full mosaic size in pixels `(width, height)`.
    pub size_px: (usize, usize),
}

/// Writes the scene's ortho, DSM and (when known) labels as GeoTIFF
/// mosaics under `<folder>/map/`, tile by tile. Every file is written
/// atomically; the same scene gives identical bytes.
pub fn export_map(scene: &dyn Scene, folder: &Path, params: &MapExportParams) -> Result<MapFiles> {
    let info = scene.info().clone();
    let gsd = params.gsd.unwrap_or(info.gsd);
    if params.tile_px == 0 {
        return Err(Error::params("map tile size must be positive"));
    }
    let tile_m = gsd * params.tile_px as f64;
    let (origin, width, height) = SceneWindow::grid(
        info.min,
        info.max,
        gsd,
        crate::scene::MAX_WINDOW_PIXELS * 64,
    )?;
    let tiles_x = width.div_ceil(params.tile_px);
    let tiles_y = height.div_ceil(params.tile_px);
    for dir in [ORTHO_DIR, DSM_DIR, LABELS_DIR] {
        if dir == LABELS_DIR && !info.has_labels {
            continue;
        }
        let d = folder.join(dir);
        std::fs::create_dir_all(&d).map_err(|e| skyloc_core::Error::io(&d, e))?;
    }
    let mut files = MapFiles {
        gsd,
        size_px: (width, height),
        ..MapFiles::default()
    };
    let options = geotiff::WriteOptions::default();
    for ty in 0..tiles_y {
        for tx in 0..tiles_x {
            // Tile corners on the snapped grid, clipped to the mosaic.
            let x0 = origin[0] + tx as f64 * tile_m;
            let y1 = origin[1] - ty as f64 * tile_m;
            let cols = params.tile_px.min(width - tx * params.tile_px);
            let rows = params.tile_px.min(height - ty * params.tile_px);
            // Request pixel centres only, so the snapped grid is exactly
            // this tile.
            let half = 0.5 * gsd;
            let min = [x0 + half, y1 - rows as f64 * gsd + half];
            let max = [x0 + cols as f64 * gsd - half, y1 - half];
            let window = scene.window(min, max, gsd)?;
            if window.width != cols || window.height != rows {
                return Err(Error::Scene(format!(
                    "scene returned a {} x {} window for a {cols} x {rows} tile",
                    window.width, window.height
                )));
            }
            let name = format!("{ty:03}_{tx:03}.tif");
            let geo = Some(window.geo());
            let crs = info.crs.clone();

            let rgb: Vec<u8> = window.rgb.iter().flatten().copied().collect();
            let mut ortho = Raster::new(cols, rows, 3, rgb)?;
            ortho.geo = geo;
            ortho.crs = crs.clone();
            let rel = format!("{ORTHO_DIR}/{name}");
            geotiff::write_u8(&folder.join(&rel), &ortho, &options)?;
            files.ortho.push(rel);

            let mut dsm = Raster::new(cols, rows, 1, window.elevation.clone())?;
            dsm.geo = geo;
            dsm.crs = crs.clone();
            dsm.nodata = Some(f64::NAN);
            let rel = format!("{DSM_DIR}/{name}");
            geotiff::write_f32(&folder.join(&rel), &dsm, &options)?;
            files.dsm.push(rel);

            if info.has_labels {
                let labels = window
                    .labels
                    .clone()
                    .unwrap_or_else(|| vec![LandCover::Unknown as u8; cols * rows]);
                let mut lab = Raster::new(cols, rows, 1, labels)?;
                lab.geo = geo;
                lab.crs = crs;
                let rel = format!("{LABELS_DIR}/{name}");
                geotiff::write_u8(&folder.join(&rel), &lab, &options)?;
                files.labels.push(rel);
            }
        }
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::SceneInfo;

    /// A 10 m x 6 m scene: colour and height encode the position.
    #[derive(Debug)]
    struct Ramp(SceneInfo);

    impl Scene for Ramp {
        fn info(&self) -> &SceneInfo {
            &self.0
        }
        fn window(&self, min: [f64; 2], max: [f64; 2], gsd: f64) -> Result<SceneWindow> {
            let (origin, width, height) = SceneWindow::grid(min, max, gsd, 1 << 20)?;
            let mut w = SceneWindow {
                origin,
                gsd,
                width,
                height,
                rgb: Vec::new(),
                elevation: Vec::new(),
                labels: Some(Vec::new()),
            };
            for r in 0..height {
                for c in 0..width {
                    let [x, y] = w.pixel_center(c, r);
                    let z = self.height_at(x, y).map_or(f32::NAN, |z| z as f32);
                    w.rgb.push([(x * 10.0) as u8, (y * 10.0) as u8, 7]);
                    w.elevation.push(z);
                    if let Some(l) = w.labels.as_mut() {
                        l.push(if x < 5.0 { 1 } else { 4 });
                    }
                }
            }
            Ok(w)
        }
        fn height_at(&self, x: f64, y: f64) -> Option<f64> {
            self.0.contains(x, y).then_some(x + 2.0 * y)
        }
    }

    #[test]
    fn export_tiles_cover_the_scene_exactly() {
        let scene = Ramp(SceneInfo {
            name: "ramp".into(),
            min: [0.0, 0.0],
            max: [10.0, 6.0],
            gsd: 0.5,
            height_range: (0.0, 22.0),
            crs: None,
            has_labels: true,
        });
        let dir = tempfile::tempdir().unwrap();
        let params = MapExportParams {
            gsd: None,
            tile_px: 8,
        };
        let files = export_map(&scene, dir.path(), &params).unwrap();
        assert_eq!(files.size_px, (20, 12));
        assert_eq!(files.ortho.len(), 3 * 2);
        assert_eq!(files.labels.len(), 6);
        // The bottom-right tile is 4 x 4 px and starts at (8 m, 2 m).
        let last = skyloc_core::raster::read_f32(dir.path().join(&files.dsm[5])).unwrap();
        assert_eq!((last.width, last.height), (4, 4));
        let [x, y] = last.pixel_to_map(0.5, 0.5).unwrap();
        assert!(
            (x - 8.25).abs() < 1e-9 && (y - 1.75).abs() < 1e-9,
            "{x} {y}"
        );
        let z = last.get(0, 0, 0).unwrap();
        assert!((f64::from(z) - (8.25 + 3.5)).abs() < 1e-5);
        let again = tempfile::tempdir().unwrap();
        export_map(&scene, again.path(), &params).unwrap();
        for f in files.ortho.iter().chain(&files.dsm) {
            assert_eq!(
                std::fs::read(dir.path().join(f)).unwrap(),
                std::fs::read(again.path().join(f)).unwrap()
            );
        }
    }
}

//! `skyloc info`: what a file is, how much it holds, where it lies.
//!
//! [`inspect`] recognises every format skyloc-core reads (point clouds:
//! PLY, PCD, LAS/LAZ, XYZ, NPY; rasters: GeoTIFF/TIFF, PNG, JPEG with world
//! files) and summarises it as a [`FileInfo`].

use crate::pointcloud::{self, Format};
use crate::{Error, Result, raster};
use serde::Serialize;
use skyloc_core::crs::Crs;
use skyloc_core::fsutil::extension_lower;
use std::path::Path;

/// What kind of data a file holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FileKind {
    /// A point cloud.
    PointCloud,
    /// A raster (image or grid).
    Raster,
}

/// Axis-aligned bounds: 3-D for point clouds, 2-D (map or pixel) for rasters.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct InfoBounds {
    /// Minimum per axis.
    pub min: Vec<f64>,
    /// Maximum per axis.
    pub max: Vec<f64>,
}

/// A summary of one file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FileInfo {
    /// Point cloud or raster.
    pub kind: FileKind,
    /// The format name (e.g. "ply", "laz", "geotiff").
    pub format: String,
    /// Points, or samples (`width * height * bands`) for rasters.
    pub count: u64,
    /// Point bounds, or the raster's map bounds (pixel bounds when it has no
    /// georeference); `None` for an empty cloud.
    pub bounds: Option<InfoBounds>,
    /// Whether `bounds` are in a map frame (always true for point clouds).
    pub georeferenced: bool,
    /// The CRS as a display string (`EPSG:32615 (WGS 84 / UTM zone 15N)`), or
    /// `None` when the file states none.
    pub crs: Option<String>,
    /// EPSG code of the CRS, when known.
    pub epsg: Option<u32>,
    /// Per-point attributes present (point clouds): colors, intensity, ...
    pub attributes: Vec<String>,
    /// `[width, height, bands]` for rasters.
    pub shape: Option<[u64; 3]>,
    /// Sample type for rasters (u8, u16, f32, ...).
    pub sample_type: Option<String>,
    /// Pixel size in map units for georeferenced rasters.
    pub pixel_size: Option<[f64; 2]>,
    /// No-data value for rasters that declare one.
    pub nodata: Option<f64>,
}

const RASTER_EXTENSIONS: &[&str] = &["tif", "tiff", "gtiff", "png", "jpg", "jpeg"];

/// Inspect a file: point clouds are read completely (so the count and
/// bounds are those of the decoded points, not of a header's claims);
/// rasters are read header-only.
pub fn inspect(path: &Path) -> Result<FileInfo> {
    // Missing, a link loop, a directory, a device or a FIFO: named here,
    // before any reader opens it.
    drop(skyloc_core::fsutil::open_regular(path)?);
    let ext = extension_lower(path);
    if RASTER_EXTENSIONS.contains(&ext.as_str()) {
        return inspect_raster(path, &ext);
    }
    if Format::from_path(path).is_some() {
        return inspect_cloud(path);
    }
    Err(Error::unsupported(
        path,
        format!(
            "unknown file type `.{ext}` (point clouds: ply pcd las laz xyz txt pts csv npy; rasters: tif tiff png jpg)"
        ),
    ))
}

fn crs_fields(crs: Option<&Crs>) -> (Option<String>, Option<u32>) {
    match crs {
        Some(c) if !c.is_empty() => (Some(c.to_string()), c.epsg),
        _ => (None, None),
    }
}

fn inspect_cloud(path: &Path) -> Result<FileInfo> {
    let cloud = pointcloud::read(path)?;
    let format = Format::from_path(path)
        .map(|f| format!("{f:?}").to_ascii_lowercase())
        .unwrap_or_default();
    let mut attributes = Vec::new();
    for (present, name) in [
        (cloud.colors.is_some(), "colors"),
        (cloud.intensity.is_some(), "intensity"),
        (cloud.normals.is_some(), "normals"),
        (cloud.classification.is_some(), "classification"),
    ] {
        if present {
            attributes.push(name.to_string());
        }
    }
    let (crs, epsg) = crs_fields(cloud.crs.as_ref());
    Ok(FileInfo {
        kind: FileKind::PointCloud,
        format,
        count: cloud.len() as u64,
        bounds: cloud.bounds().map(|b| InfoBounds {
            min: b.min.to_vec(),
            max: b.max.to_vec(),
        }),
        georeferenced: true,
        crs,
        epsg,
        attributes,
        shape: None,
        sample_type: None,
        pixel_size: None,
        nodata: None,
    })
}

fn inspect_raster(path: &Path, ext: &str) -> Result<FileInfo> {
    let info = raster::read_info(path)?;
    let format = match ext {
        "tif" | "tiff" | "gtiff" if info.geo.is_some() => "geotiff",
        "tif" | "tiff" | "gtiff" => "tiff",
        "jpg" | "jpeg" => "jpeg",
        other => other,
    }
    .to_string();
    let (min, max) = info
        .map_bounds()
        .unwrap_or(([0.0, 0.0], [info.width as f64, info.height as f64]));
    let (crs, epsg) = crs_fields(info.crs.as_ref());
    Ok(FileInfo {
        kind: FileKind::Raster,
        format,
        count: (info.width as u64) * (info.height as u64) * (info.bands as u64),
        bounds: Some(InfoBounds {
            min: min.to_vec(),
            max: max.to_vec(),
        }),
        georeferenced: info.geo.is_some(),
        crs,
        epsg,
        attributes: Vec::new(),
        shape: Some([info.width as u64, info.height as u64, info.bands as u64]),
        sample_type: Some(info.sample_type.clone()),
        pixel_size: info.geo.map(|g| g.pixel_size()),
        nodata: info.nodata,
    })
}

impl FileInfo {
    /// A short human-readable summary (several lines).
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        let kind = match self.kind {
            FileKind::PointCloud => "point cloud",
            FileKind::Raster => "raster",
        };
        s.push_str(&format!("kind:    {kind} ({})\n", self.format));
        match self.shape {
            Some([w, h, b]) => s.push_str(&format!(
                "size:    {w} x {h} x {b} ({})\n",
                self.sample_type.as_deref().unwrap_or("?")
            )),
            None => s.push_str(&format!("points:  {}\n", self.count)),
        }
        if !self.attributes.is_empty() {
            s.push_str(&format!("attrs:   {}\n", self.attributes.join(", ")));
        }
        if let Some(b) = &self.bounds {
            let fmt = |v: &[f64]| {
                v.iter()
                    .map(|x| format!("{x:.3}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            let frame = if self.georeferenced { "" } else { " (pixels)" };
            s.push_str(&format!(
                "bounds:  [{}] .. [{}]{frame}\n",
                fmt(&b.min),
                fmt(&b.max)
            ));
        }
        if let Some(p) = self.pixel_size {
            s.push_str(&format!("pixel:   {} x {}\n", p[0], p[1]));
        }
        if let Some(n) = self.nodata {
            s.push_str(&format!("nodata:  {n}\n"));
        }
        s.push_str(&format!(
            "crs:     {}\n",
            self.crs.as_deref().unwrap_or("none stated")
        ));
        s
    }
}

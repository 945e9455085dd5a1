//! `skyloc generate`: built-in synthetic data, so every command can be tried
//! on a fresh machine with no data and no downloads.

use clap::Subcommand;
use skyloc_core::crs::Crs;
use skyloc_core::pointcloud::PointCloud;
use skyloc_core::raster::{GeoTransform, Raster};
use skyloc_core::rng::SplitMix64;
use skyloc_io::pointcloud::{self, WriteOptions};
use skyloc_io::raster::geotiff;
use std::path::PathBuf;

/// Ground sampling distance of the generated terrain cloud, metres.
const TERRAIN_SPACING_M: f64 = 0.5;
/// Largest number of points `generate cloud` accepts.
const MAX_POINTS: usize = 200_000_000;

#[derive(Debug, Subcommand)]
pub enum GenerateCommand {
    /// The reference keypoint network of the matching stage's learned
    /// plug-in (Harris corners + 3x3x8 gradient histograms, built by hand,
    /// the `keypoints` contract of docs/MATCH.md), as ONNX: a template for
    /// `--keypoint-model` and a test of the path.
    KeypointModel {
        /// Output ONNX file.
        #[arg(short, long)]
        output: PathBuf,
    },
    /// A seeded synthetic aerial-LiDAR-like cloud: rolling terrain with flat
    /// roofed buildings and trees, coloured, with intensity and ASPRS classes.
    Cloud {
        /// Output file (ply, pcd, xyz, npy).
        #[arg(short, long)]
        output: PathBuf,
        /// Number of points.
        #[arg(long, default_value_t = 100_000)]
        points: usize,
        /// Random seed.
        #[arg(long, default_value_t = 7)]
        seed: u64,
    },
    /// A georeferenced float32 DSM GeoTIFF of the same synthetic terrain
    /// (heights in metres, tiled, deflate-compressed).
    Dsm {
        /// Output GeoTIFF.
        #[arg(short, long)]
        output: PathBuf,
        /// Width and height in pixels.
        #[arg(long, default_value_t = 512)]
        size: usize,
        /// Pixel size in metres.
        #[arg(long, default_value_t = TERRAIN_SPACING_M)]
        pixel: f64,
        /// EPSG code of the map frame (default: WGS 84 / UTM zone 15N).
        #[arg(long, default_value_t = DEFAULT_EPSG)]
        epsg: u32,
        /// Easting and northing of the top-left corner.
        #[arg(long, num_args = 2, default_values_t = [DEFAULT_ORIGIN[0], DEFAULT_ORIGIN[1]])]
        origin: Vec<f64>,
    },
}

/// WGS 84 / UTM zone 15N, the zone of the Brighton survey.
const DEFAULT_EPSG: u32 = 32615;
/// A top-left corner in zone 15N (Duluth, MN).
const DEFAULT_ORIGIN: [f64; 2] = [570_000.0, 5_185_000.0];
/// Largest DSM side accepted, pixels.
const MAX_DSM_SIZE: usize = 16_384;

pub fn run(cmd: GenerateCommand) -> anyhow::Result<()> {
    match cmd {
        GenerateCommand::KeypointModel { output } => {
            let graph = skyloc_match::learned::reference_graph()?;
            skyloc_nn::onnx::write_onnx(&graph, &output)?;
            eprintln!(
                "wrote the {} keypoint network ({} parameters) to {}",
                skyloc_match::learned::REFERENCE_ARCHITECTURE,
                graph.param_count(),
                output.display()
            );
        }
        GenerateCommand::Cloud {
            output,
            points,
            seed,
        } => {
            anyhow::ensure!(
                points > 0 && points <= MAX_POINTS,
                "--points must be in 1..={MAX_POINTS}"
            );
            let cloud = synthetic_terrain_cloud(points, seed);
            pointcloud::write(&output, &cloud, &WriteOptions::default())?;
            eprintln!("wrote {} points to {}", cloud.len(), output.display());
        }
        GenerateCommand::Dsm {
            output,
            size,
            pixel,
            epsg,
            origin,
        } => {
            anyhow::ensure!(
                size > 0 && size <= MAX_DSM_SIZE,
                "--size must be in 1..={MAX_DSM_SIZE}"
            );
            anyhow::ensure!(pixel > 0.0 && pixel.is_finite(), "--pixel must be > 0");
            let [x0, y0] = [origin[0], origin[1]];
            let mut data = Vec::with_capacity(size * size);
            for row in 0..size {
                for col in 0..size {
                    // Local terrain coordinates (x east, y north from the
                    // bottom-left), sampled at pixel centres.
                    let x = (col as f64 + 0.5) * pixel;
                    let y = (size as f64 - row as f64 - 0.5) * pixel;
                    data.push(terrain_height(x, y) as f32);
                }
            }
            let mut raster = Raster::new(size, size, 1, data)?;
            raster.geo = Some(GeoTransform::north_up(x0, y0, pixel, pixel));
            raster.crs = Some(Crs::from_epsg(epsg));
            geotiff::write_f32(&output, &raster, &geotiff::WriteOptions::default())?;
            eprintln!("wrote a {size} x {size} DSM to {}", output.display());
        }
    }
    Ok(())
}

/// Ground height of the synthetic terrain at local position `(x, y)`, metres.
fn terrain_height(x: f64, y: f64) -> f64 {
    8.0 * (x / 97.0).sin() * (y / 131.0).cos() + 3.0 * ((x + 2.0 * y) / 41.0).sin() + 120.0
}

/// ASPRS classes used by the generator.
const CLASS_GROUND: u8 = 2;
const CLASS_VEGETATION: u8 = 5;
const CLASS_BUILDING: u8 = 6;

struct Building {
    cx: f64,
    cy: f64,
    half_w: f64,
    half_l: f64,
    height: f64,
}

/// A synthetic aerial scan over a square of side `sqrt(points) * spacing`.
pub fn synthetic_terrain_cloud(points: usize, seed: u64) -> PointCloud {
    let mut rng = SplitMix64::new(seed);
    let side = (points as f64).sqrt() * TERRAIN_SPACING_M;
    let terrain = terrain_height;
    let n_buildings = ((side / 60.0).powi(2) as usize).clamp(1, 10_000);
    let buildings: Vec<Building> = (0..n_buildings)
        .map(|_| Building {
            cx: rng.uniform() * side,
            cy: rng.uniform() * side,
            half_w: 5.0 + 15.0 * rng.uniform(),
            half_l: 5.0 + 15.0 * rng.uniform(),
            height: 4.0 + 30.0 * rng.uniform(),
        })
        .collect();
    let mut positions = Vec::with_capacity(points);
    let mut colors = Vec::with_capacity(points);
    let mut intensity = Vec::with_capacity(points);
    let mut classification = Vec::with_capacity(points);
    for _ in 0..points {
        let x = rng.uniform() * side;
        let y = rng.uniform() * side;
        let ground = terrain(x, y);
        let roof = buildings
            .iter()
            .find(|b| (x - b.cx).abs() <= b.half_w && (y - b.cy).abs() <= b.half_l);
        let tree = ((x / 7.0).sin() * (y / 5.0).cos()) > 0.85;
        let (z, rgb, class) = match roof {
            Some(b) => (ground + b.height, [150u8, 80, 70], CLASS_BUILDING),
            None if tree => (
                ground + 6.0 + 4.0 * rng.uniform(),
                [40, 110, 40],
                CLASS_VEGETATION,
            ),
            None => (ground, [120, 140, 90], CLASS_GROUND),
        };
        let shade = 0.8 + 0.2 * rng.uniform();
        positions.push([x, y, z]);
        colors.push(rgb.map(|c| PointCloud::color8_to_16((f64::from(c) * shade) as u8)));
        intensity.push((shade * 1000.0) as f32);
        classification.push(class);
    }
    PointCloud {
        positions,
        colors: Some(colors),
        intensity: Some(intensity),
        normals: None,
        classification: Some(classification),
        crs: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn generator_is_deterministic_and_sized() {
        let a = synthetic_terrain_cloud(1000, 3);
        let b = synthetic_terrain_cloud(1000, 3);
        assert_eq!(a, b);
        assert_eq!(a.len(), 1000);
        assert_ne!(a, synthetic_terrain_cloud(1000, 4));
        a.validate().unwrap();
    }
}

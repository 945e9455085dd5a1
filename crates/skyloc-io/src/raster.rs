//! Raster files: GeoTIFF and images with world files, read into
//! [`Raster`](skyloc_core::raster::Raster) with their georeference, and the
//! tiled DSM reader. The pixel convention is skyloc-core's
//! ([`skyloc_core::raster`]).

use skyloc_core::raster::{GeoTransform, Raster};

pub mod geotiff;
pub mod worldfile;

mod io;
pub use io::{Dsm, RasterInfo, read_f32, read_info, read_u8};

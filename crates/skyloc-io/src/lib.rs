//! # skyloc-io
//!
//! The file formats of skyloc, on top of skyloc-core's in-memory types:
//!
//! * [`pointcloud`]: PLY, PCD, LAS / LAZ, XYZ text and NPY to and from
//!   [`PointCloud`](skyloc_core::pointcloud::PointCloud), with the CRS the
//!   file declares;
//! * [`raster`]: GeoTIFF (any sample type, tiled or striped, compressed,
//!   GeoKeys incl. vertical units) and images with world files to
//!   [`Raster`](skyloc_core::raster::Raster) + georeference, and the tiled
//!   [`Dsm`](raster::Dsm) reader;
//! * [`flight`]: the flight folder (frames, poses, camera) every stage
//!   reads and writes;
//! * [`info`]: a summary of any supported file (`skyloc info`).
//!
//! Errors are skyloc-core's [`Error`]: file errors (the OS, malformed
//! contents, unsupported features) are defined once, in core, beside the
//! file-system rules (`skyloc_core::fsutil`) every reader here follows. They
//! name the file and the byte or line where reading went wrong.
#![deny(missing_docs)]

pub mod flight;
pub mod info;
pub mod pointcloud;
pub mod raster;

pub use skyloc_core::{Classify, Error, ErrorKind, Location, ParseError, Result};

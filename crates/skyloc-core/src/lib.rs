//! # skyloc-core
//!
//! The foundation every skyloc stage builds on: the conventions (frames,
//! units, pose and quaternion layout; see `docs/CONVENTIONS.md`), rigid and
//! similarity transforms, pinhole cameras and their ground footprints,
//! geodesy (WGS-84, ECEF, ENU, UTM, Web Mercator, geodesic distances), CRS
//! labels, polygons, the in-memory [`PointCloud`](pointcloud::PointCloud) and
//! [`Raster`](raster::Raster) types, one seeded RNG, and the file-system
//! rules every reader and writer follows (regular files only, atomic
//! writes). It compiles no image, TIFF or LAZ code: the file formats are in
//! `skyloc-io`, so a crate that needs only geometry (skyloc-icp,
//! skyloc-metrics) does not build them.
//!
//! ## Frames
//!
//! * A [`Pose`](pose::Pose) maps **world to camera**: `x_cam = R x_world + t`;
//!   its quaternion is scalar-first `(w, x, y, z)`, unit, with `w >= 0`.
//! * The camera frame is the computer-vision one: x right, y down, z forward
//!   along the optical axis.
//! * World frames are right-handed and metric (local ENU, UTM easting /
//!   northing / height, or a dataset's own metric frame) unless a file format
//!   says otherwise; point clouds keep the coordinates of their file.
//!
//! All errors are [`Error`]; I/O errors name the file and the byte offset or
//! line where reading went wrong.
#![deny(missing_docs)]

pub mod camera;
pub mod crs;
pub mod elevation;
pub mod error;
pub mod fsutil;
pub mod geodesy;
pub mod guard;
pub mod pointcloud;
pub mod polygon;
pub mod pose;
pub mod raster;
pub mod rng;
pub mod testing;

pub use error::{Classify, Error, ErrorKind, Location, ParseError, Result, io_kind};

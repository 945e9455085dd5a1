//! Readers and writers for the point-cloud formats the field uses.
//!
//! Coordinates are kept exactly as the file gives them, after applying any
//! scale/offset the format defines (LAS), in `f64`; the file's CRS is
//! recorded in [`PointCloud::crs`](skyloc_core::pointcloud::PointCloud::crs)
//! when the file says.
//!
//! | format | read | write |
//! |---|---|---|
//! | PLY | ascii, binary LE/BE, any property order | ascii, binary LE/BE |
//! | PCD | ascii, binary, binary_compressed | ascii, binary |
//! | LAS / LAZ | 1.0-1.4, point formats 0-10 | - |
//! | XYZ text | `x y z [r g b]` / `x,y,z,...` | yes |
//! | NPY | N x 3 (or N x k, first 3 used), f32/f64, C or Fortran order | N x 3 f64 |

//!
//! Every reader loads the whole file with [`fsutil::read_file`] and parses
//! the slice; every writer goes through [`fsutil::write_atomic`], so a failed
//! write never leaves a half-written file. [`read`] and [`write()`] dispatch
//! on the file's extension (and, for reading, its first bytes).

use crate::{Error, Result};
use skyloc_core::fsutil;
use skyloc_core::pointcloud::{COLOR8_TO_16, PointCloud};
use std::path::Path;

pub mod las;
pub mod npy;
pub mod pcd;
pub mod ply;
pub mod xyz;

/// The decoding machinery the readers share.
mod io;
pub use io::Precision;
pub use pcd::PcdEncoding;
pub use ply::PlyEncoding;

/// A point-cloud file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Format {
    /// Stanford PLY (`.ply`).
    Ply,
    /// Point Cloud Library PCD (`.pcd`).
    Pcd,
    /// ASPRS LAS (`.las`).
    Las,
    /// LASzip-compressed LAS (`.laz`).
    Laz,
    /// Plain text, one point per line (`.xyz`, `.txt`, `.pts`, `.csv`).
    Xyz,
    /// NumPy array (`.npy`).
    Npy,
}

/// Bytes read from a file whose extension is not known, for sniffing.
const SNIFF_LEN: u64 = 512;
/// Offset of the point data format id in a LAS header.
const LAS_POINT_FORMAT_OFFSET: usize = 104;
/// Bit set in the LAS point data format id of LASzip-compressed files.
const LAZ_COMPRESSED_BIT: u8 = 0x80;

impl Format {
    /// The format named by a path's extension (case-insensitive), if any.
    pub fn from_extension(path: &Path) -> Option<Self> {
        match fsutil::extension_lower(path).as_str() {
            "ply" => Some(Self::Ply),
            "pcd" => Some(Self::Pcd),
            "las" => Some(Self::Las),
            "laz" => Some(Self::Laz),
            "xyz" | "txt" | "pts" | "csv" => Some(Self::Xyz),
            "npy" => Some(Self::Npy),
            _ => None,
        }
    }

    /// The format of a file: from its extension, or else by sniffing its
    /// first bytes (see [`Format::sniff`]). `None` when neither tells, or
    /// the file cannot be opened.
    pub fn from_path(path: &Path) -> Option<Self> {
        if let Some(f) = Self::from_extension(path) {
            return Some(f);
        }
        let file = fsutil::open_regular(path).ok()?;
        let mut head = Vec::new();
        std::io::Read::read_to_end(&mut std::io::Read::take(file, SNIFF_LEN), &mut head).ok()?;
        Self::sniff(&head)
    }

    /// The format announced by the first bytes of a file: `ply` (PLY),
    /// `# .PCD` or a leading `VERSION`/`FIELDS` keyword (PCD), `LASF` (LAS,
    /// or LAZ when the point format's compression bit is set), `\x93NUMPY`
    /// (NPY). Text formats without a magic (XYZ) are never sniffed.
    pub fn sniff(bytes: &[u8]) -> Option<Self> {
        if bytes.starts_with(b"ply\n") || bytes.starts_with(b"ply\r\n") {
            return Some(Self::Ply);
        }
        if bytes.starts_with(b"LASF") {
            let compressed = bytes
                .get(LAS_POINT_FORMAT_OFFSET)
                .is_some_and(|b| b & LAZ_COMPRESSED_BIT != 0);
            return Some(if compressed { Self::Laz } else { Self::Las });
        }
        if bytes.starts_with(npy::MAGIC) {
            return Some(Self::Npy);
        }
        if pcd::looks_like_pcd(bytes) {
            return Some(Self::Pcd);
        }
        None
    }
}

/// Options of [`write()`].
///
/// The default is lossless for positions: binary little-endian PLY, binary
/// PCD and `f64` positions. Choose [`Precision::F32`] for files half the size
/// that other tools (Open3D, PCL, CloudCompare) read as plain `float`; it
/// loses precision on projected coordinates (UTM) beyond a few millimetres.
///
/// PLY and PCD store colours with 8 bits per channel: 16-bit colour
/// precision is lost on writing (`c8 = PointCloud::color16_to_8(c16)`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WriteOptions {
    /// Encoding of PLY files.
    pub ply: PlyEncoding,
    /// Encoding of PCD files.
    pub pcd: pcd::PcdEncoding,
    /// Precision of written positions (PLY, PCD, XYZ text, NPY).
    pub position_precision: Precision,
}

/// Read a point cloud from a file of any supported format.
///
/// The format comes from the file's content when it has a magic (PLY, PCD,
/// LAS/LAZ, NPY), else from its extension (XYZ text). Errors name the file
/// and the byte or line where parsing failed; a file of no known format is
/// [`Error::Unsupported`].
pub fn read(path: &Path) -> Result<PointCloud> {
    let bytes = fsutil::read_file(path)?;
    let format = Format::sniff(&bytes)
        .or_else(|| Format::from_extension(path))
        .ok_or_else(|| {
            Error::unsupported(
                path,
                "unknown point-cloud format (expected PLY, PCD, LAS, LAZ, XYZ text or NPY)",
            )
        })?;
    let parsed = match format {
        Format::Ply => ply::read_bytes(&bytes),
        Format::Pcd => pcd::read_bytes(&bytes),
        Format::Las | Format::Laz => las::read_bytes(&bytes),
        Format::Xyz => xyz::read_bytes(&bytes),
        Format::Npy => npy::read_bytes(&bytes),
    };
    parsed.map_err(|e| e.in_file(path))
}

/// Write a point cloud to a file, in the format its extension names
/// (`.ply`, `.pcd`, `.xyz`/`.txt`/`.pts` space separated, `.csv` comma
/// separated, `.npy`). The file is written atomically.
///
/// Writing LAS/LAZ, or to an unknown extension, is [`Error::Unsupported`];
/// a cloud whose attributes do not have one entry per point is
/// [`Error::InvalidArgument`]. Each format keeps what it can: PLY all
/// attributes; PCD all; XYZ positions and colours; NPY positions only.
pub fn write(path: &Path, cloud: &PointCloud, options: &WriteOptions) -> Result<()> {
    cloud.validate()?;
    let format = Format::from_extension(path)
        .ok_or_else(|| Error::unsupported(path, "unknown point-cloud extension for writing"))?;
    let precision = options.position_precision;
    let io = |e: std::io::Error| Error::io(path, e);
    match format {
        Format::Las | Format::Laz => Err(Error::unsupported(path, "writing LAS/LAZ")),
        Format::Ply => fsutil::write_atomic(path, |w| {
            ply::write(w, cloud, options.ply, precision).map_err(io)
        }),
        Format::Pcd => fsutil::write_atomic(path, |w| {
            pcd::write(w, cloud, options.pcd, precision).map_err(io)
        }),
        Format::Xyz => {
            let separator = if fsutil::extension_lower(path) == "csv" {
                ','
            } else {
                ' '
            };
            fsutil::write_atomic(path, |w| {
                xyz::write(w, cloud, precision, separator).map_err(io)
            })
        }
        Format::Npy => fsutil::write_atomic(path, |w| npy::write(w, cloud, precision).map_err(io)),
    }
}

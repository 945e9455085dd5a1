//! The keypoint detector and descriptor of the matching stage, behind one
//! trait: SIFT ([`SiftParams`], built in) or a network the user brings as
//! an ONNX file ([`crate::learned`], feature `learned`). The map and the
//! frame must be described by the same detector (matching refuses
//! descriptors of different lengths).

use crate::Result;
use crate::gray::Gray;
use crate::sift::{self, Features, SiftParams};

/// Keypoints and descriptors of a grey image.
pub trait Detector: Sync + std::fmt::Debug {
    /// Keypoints of `image` (its pixels, pixel-centre convention) with
    /// their descriptors, only where `mask` (row-major, one per pixel) is
    /// true. Deterministic: the same image gives the same features.
    fn detect(&self, image: &Gray, mask: Option<&[bool]>) -> Result<Features>;
    /// A short name for logs and run keys (e.g. `sift`, a model's digest).
    fn label(&self) -> String;
}

impl Detector for SiftParams {
    fn detect(&self, image: &Gray, mask: Option<&[bool]>) -> Result<Features> {
        sift::detect(image, mask, self)
    }

    fn label(&self) -> String {
        "sift".into()
    }
}

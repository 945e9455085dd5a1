//! skyloc-enhance: low-light image enhancement.
#![deny(missing_docs)]

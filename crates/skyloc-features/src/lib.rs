//! skyloc-features: EffiVGG descriptors.
#![deny(missing_docs)]

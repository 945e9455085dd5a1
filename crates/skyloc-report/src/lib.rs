//! skyloc-report: the pieces of an evaluation report that are not numbers.
//!
//! - [`doc`]: a report [`Document`](doc::Document) (headings, paragraphs,
//!   tables with grouped headers, figures) rendered to Markdown and to one
//!   self-contained HTML page (pictures referenced by relative path).
//! - [`figures`]: picture composites with the `image` crate: retrieval
//!   strips (a query and its top-K tiles framed right / semi-right /
//!   wrong), before/after rows, map mosaics from tiles.
//! - [`track`]: an SVG plot of trajectories over a map picture, with error
//!   segments between estimate and ground truth.
//! - `rerun` (feature `rerun`): `.rrd` recordings for the Rerun viewer
//!   (map cloud, trajectories, cameras with their pictures, errors).
//!
//! # Frames
//!
//! [`track`] draws in a planar frame with **y pointing down** (the
//! dataset's "loc" frame: metres from the map's top-left corner, x east,
//! y south, `docs/DATASET.md`); callers convert world (x east, y north)
//! coordinates first. Pictures are row-major RGB8, origin top-left.
#![deny(missing_docs)]

pub mod doc;
pub mod error;
pub mod figures;
#[cfg(feature = "rerun")]
pub mod rerun;
pub mod track;

pub use error::{Error, Result};

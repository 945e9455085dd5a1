//! Input converters: real surveys and published datasets to the flight
//! folder model ([`skyloc_core::flight::Flight`]).

pub mod odm;
pub mod visloc;

//! Input converters: real surveys and published datasets to the flight
//! folder model ([`skyloc_io::flight::Flight`]).

pub mod odm;
pub mod visloc;

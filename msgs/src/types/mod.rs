//! The message types. Field names are the wire format: change them only with SCHEMA_VERSION.
//! One file per side of the contract; the header, the invariants check and `message!` here.

use std::time::{SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};

use crate::error::DecodeError;

/// The wire schema version this build speaks.
pub const SCHEMA_VERSION: u16 = 3;

/// What every message carries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// Wire schema version.
    pub schema: u16,
    /// Per-publisher sequence number.
    pub seq: u64,
    /// The source's sim time (seconds since the episode started).
    pub sim_time: f64,
    /// The source's wall time (nanoseconds since the Unix epoch).
    pub wall_time_ns: u64,
}

impl Header {
    /// A header stamped with the current wall time.
    pub fn new(seq: u64, sim_time: f64) -> Self {
        let wall_time_ns = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
        Self { schema: SCHEMA_VERSION, seq, sim_time, wall_time_ns }
    }
}

/// A message with a header and invariants checked on decode.
pub trait Message {
    /// The header.
    fn header(&self) -> &Header;
    /// Checks the invariants decoding cannot (finiteness, shapes).
    fn validate(&self) -> Result<(), DecodeError> {
        Ok(())
    }
}

pub(crate) fn finite(field: &'static str, values: &[f64]) -> Result<(), DecodeError> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(DecodeError::NonFinite(field))
    }
}

macro_rules! message {
    ($t:ty) => {
        impl Message for $t {
            fn header(&self) -> &Header {
                &self.header
            }
        }
    };
    ($t:ty, |$s:ident| $body:block) => {
        impl Message for $t {
            fn header(&self) -> &Header {
                &self.header
            }
            fn validate(&$s) -> Result<(), DecodeError> $body
        }
    };
}

mod delivery;
mod plant;
mod policy;
mod run;

pub use delivery::*;
pub use plant::*;
pub use policy::*;
pub use run::*;

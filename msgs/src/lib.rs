//! timeless-msgs: the wire contract between timeless processes.
//!
//! Every message is a serde type encoded as CBOR (self-describing: Python reads it with `cbor2`,
//! no generated code) and carries a [`Header`]: schema version, sequence number, the source's
//! sim time and wall time. Key expressions live under `timeless/<ns>/…` and are built only by
//! [`Keys`]. Decoding never panics: malformed bytes are a [`DecodeError`].

mod codec;
mod error;
mod keys;
mod types;

pub use codec::{decode, encode};
pub use error::DecodeError;
pub use keys::{key_table_json, may_read, security_key_table, KeyEntry, KeyError, Keys, ReadError, Service, Topic};
pub use keys::{ALL_NODES, KEY_TABLE, MAX_ROBOTS, NODES, ROBOT_NODES};
pub use types::*;

//! The one codec: CBOR via ciborium, with a schema-version check.

use serde::de::DeserializeOwned;
use serde::Serialize;
use thiserror::Error;

use crate::types::{Message, SCHEMA_VERSION};

/// Why bytes could not be turned into a message.
#[derive(Debug, Error)]
pub enum DecodeError {
    /// Not CBOR, truncated, or not the expected message shape.
    #[error("malformed message: {0}")]
    Malformed(String),
    /// A message from another schema version.
    #[error("schema version {found}, expected {expected}")]
    Schema {
        /// Version in the message.
        found: u16,
        /// Version this build speaks.
        expected: u16,
    },
    /// A numeric field that must be finite was not.
    #[error("non-finite value in `{0}`")]
    NonFinite(&'static str),
}

/// Encodes a message as CBOR.
pub fn encode<T: Serialize>(msg: &T) -> Vec<u8> {
    let mut out = Vec::with_capacity(128);
    ciborium::into_writer(msg, &mut out).expect("writing CBOR into a Vec cannot fail");
    out
}

/// Decodes and validates a message; never panics on any input.
pub fn decode<T: DeserializeOwned + Message>(bytes: &[u8]) -> Result<T, DecodeError> {
    let msg: T = ciborium::from_reader(bytes).map_err(|e| DecodeError::Malformed(e.to_string()))?;
    let schema = msg.header().schema;
    if schema != SCHEMA_VERSION {
        return Err(DecodeError::Schema { found: schema, expected: SCHEMA_VERSION });
    }
    msg.validate()?;
    Ok(msg)
}

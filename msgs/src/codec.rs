//! The one codec: CBOR via ciborium, with a schema-version check.

use serde::de::DeserializeOwned;
use serde::Serialize;

use crate::error::DecodeError;
use crate::types::{Message, SCHEMA_VERSION};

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

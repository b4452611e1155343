//! Why bytes are not a message: the one error of decoding.

use thiserror::Error;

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

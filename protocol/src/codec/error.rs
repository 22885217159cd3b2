//! Typed errors of the codec. Receivers count each kind under the diagnostics name
//! [`DecodeError::counter_name`] gives.

use crate::msg::diag::names;
use crate::validate::ValidationError;

/// Why a payload was not accepted. Every bad input maps to one of these; none panics.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    /// Larger than [`MAX_PAYLOAD_BYTES`](super::MAX_PAYLOAD_BYTES); not parsed at all.
    #[error("payload of {len} bytes exceeds the {max}-byte limit")]
    TooLarge {
        /// Payload length.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// The header's schema version is not the one this build speaks.
    #[error("schema version {found} is not {}", crate::header::SCHEMA_VERSION)]
    UnknownSchema {
        /// The version the payload carries.
        found: u16,
    },
    /// Not a CBOR encoding of the expected message (bad CBOR, missing or mistyped field,
    /// unknown enum string, invalid name, trailing bytes).
    #[error("malformed payload: {0}")]
    Malformed(String),
    /// Well-formed, but a value is non-finite, out of range or otherwise invalid.
    #[error("invalid message: {0}")]
    Invalid(#[from] ValidationError),
}

impl DecodeError {
    /// The diagnostics counter a receiver increments for this error.
    pub fn counter_name(&self) -> &'static str {
        match self {
            DecodeError::TooLarge { .. } => names::RX_OVERSIZE,
            DecodeError::UnknownSchema { .. } => names::RX_UNKNOWN_SCHEMA,
            DecodeError::Malformed(_) => names::RX_MALFORMED,
            DecodeError::Invalid(_) => names::RX_INVALID,
        }
    }
}

/// Why a message was not encoded. The sender has a bug; the message must not go out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EncodeError {
    /// The message fails its own validation (non-finite or out-of-range value, ...).
    #[error("refusing to encode an invalid message: {0}")]
    Invalid(#[from] ValidationError),
    /// The encoding would exceed [`MAX_PAYLOAD_BYTES`](super::MAX_PAYLOAD_BYTES).
    #[error("encoded message of {len} bytes exceeds the {max}-byte limit")]
    TooLarge {
        /// Encoded length.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// The CBOR serializer failed (allocation failure).
    #[error("CBOR encoding failed: {0}")]
    Cbor(String),
}

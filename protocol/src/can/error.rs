//! Typed errors of the IRL-1 frame layouts.

use super::id::FunctionCode;

/// Why a value could not be put into a frame, or a frame could not be read.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CanLayoutError {
    /// A value to encode is NaN or infinite.
    #[error("`{field}` is not finite")]
    NonFinite {
        /// The field.
        field: &'static str,
    },
    /// A value to encode does not fit the field's fixed-point range (never saturated).
    #[error("`{field}` = {value} is outside the encodable range [{min}, {max}]")]
    OutOfRange {
        /// The field.
        field: &'static str,
        /// The refused value.
        value: f64,
        /// Smallest encodable value.
        min: f64,
        /// Largest encodable value.
        max: f64,
    },
    /// The frame's id carries another function code than the layout expects.
    #[error("expected function {expected:?}, frame has function code {found}")]
    WrongFunction {
        /// The layout's function.
        expected: FunctionCode,
        /// The code in the frame's id.
        found: u8,
    },
    /// The id's function code is not assigned.
    #[error("function code {0} is not assigned")]
    UnknownFunction(u8),
    /// A node id outside 1..=63 where a device or host id is needed.
    #[error("node id {0} is not in 1..=63")]
    BadNode(u8),
    /// The frame's data length is not the layout's.
    #[error("expected {expected} data bytes, frame has {found}")]
    WrongLength {
        /// The layout's length.
        expected: usize,
        /// The frame's.
        found: usize,
    },
    /// An enumerated byte has no meaning.
    #[error("`{field}` has unknown code {value}")]
    UnknownCode {
        /// The field.
        field: &'static str,
        /// The byte.
        value: u8,
    },
    /// Reserved flag bits are set.
    #[error("`{field}` has reserved bits {bits:#04x} set")]
    ReservedBits {
        /// The field.
        field: &'static str,
        /// The offending bits.
        bits: u8,
    },
    /// A raw value reserved as invalid (`i16::MIN`) was received.
    #[error("`{field}` holds the reserved value -32768")]
    ReservedValue {
        /// The field.
        field: &'static str,
    },
}

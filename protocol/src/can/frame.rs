//! A classic CAN 2.0A data frame (11-bit identifier, 0 to 8 data bytes).

use serde::{Deserialize, Serialize};

/// An 11-bit CAN identifier (0..=0x7FF). Lower values win arbitration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(try_from = "u16", into = "u16")]
pub struct CanId(u16);

impl CanId {
    /// The largest standard identifier.
    pub const MAX: u16 = 0x7FF;

    /// An identifier, refused if it does not fit in 11 bits.
    pub fn new(raw: u16) -> Result<Self, CanFrameError> {
        if raw <= Self::MAX {
            Ok(CanId(raw))
        } else {
            Err(CanFrameError::IdOutOfRange(raw))
        }
    }

    /// The identifier made of the low 11 bits of `raw` (for ids computed from parts that
    /// are range-checked already, where a `Result` could never be an error).
    pub const fn masked(raw: u16) -> Self {
        CanId(raw & Self::MAX)
    }

    /// The raw 11-bit value.
    pub fn raw(self) -> u16 {
        self.0
    }
}

impl TryFrom<u16> for CanId {
    type Error = CanFrameError;
    fn try_from(raw: u16) -> Result<Self, Self::Error> {
        CanId::new(raw)
    }
}

impl From<CanId> for u16 {
    fn from(id: CanId) -> u16 {
        id.0
    }
}

/// Why a frame could not be built.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CanFrameError {
    /// The identifier does not fit in 11 bits.
    #[error("CAN id {0:#x} does not fit in 11 bits")]
    IdOutOfRange(u16),
    /// More than 8 data bytes.
    #[error("a classic CAN frame carries at most 8 data bytes, got {0}")]
    TooLong(usize),
}

/// A classic CAN data frame. Construction checks the id and length, so every value of this
/// type can go on a bus.
///
/// Serialised as `{"id": <u16>, "data": <0..=8 bytes>}` (a CBOR byte string); deserialisation
/// goes through [`CanFrame::new`], so a frame decoded from the wire is checked like any other.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(try_from = "wire::CanFrameWire", into = "wire::CanFrameWire")]
pub struct CanFrame {
    id: CanId,
    len: u8,
    data: [u8; 8],
}

impl CanFrame {
    /// A data frame with `data` (at most 8 bytes).
    pub fn new(id: CanId, data: &[u8]) -> Result<Self, CanFrameError> {
        if data.len() > 8 {
            return Err(CanFrameError::TooLong(data.len()));
        }
        let mut buf = [0u8; 8];
        buf[..data.len()].copy_from_slice(data);
        Ok(CanFrame {
            id,
            len: data.len() as u8,
            data: buf,
        })
    }

    /// A data frame from a fixed-size array; the length is checked at compile time.
    pub const fn from_array<const N: usize>(id: CanId, data: [u8; N]) -> Self {
        const { assert!(N <= 8, "a classic CAN frame carries at most 8 data bytes") };
        let mut buf = [0u8; 8];
        let mut i = 0;
        while i < N {
            buf[i] = data[i];
            i += 1;
        }
        CanFrame {
            id,
            len: N as u8,
            data: buf,
        }
    }

    /// The identifier.
    pub fn id(&self) -> CanId {
        self.id
    }

    /// The data bytes (length 0 to 8).
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }
}

/// The serialised form of [`CanFrame`]: the id and only the bytes in use.
mod wire {
    use serde::de::{self, SeqAccess, Visitor};
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    use super::{CanFrame, CanFrameError, CanId};

    #[derive(Serialize, Deserialize)]
    pub(super) struct CanFrameWire {
        id: CanId,
        data: Payload,
    }

    impl TryFrom<CanFrameWire> for CanFrame {
        type Error = CanFrameError;
        fn try_from(w: CanFrameWire) -> Result<Self, Self::Error> {
            CanFrame::new(w.id, &w.data.0)
        }
    }

    impl From<CanFrame> for CanFrameWire {
        fn from(f: CanFrame) -> Self {
            CanFrameWire {
                id: f.id,
                data: Payload(f.data().to_vec()),
            }
        }
    }

    /// Data bytes: written as a byte string; read from a byte string or, for formats
    /// without one, a sequence of at most 9 integers (one more than allowed, so the
    /// length check in [`CanFrame::new`] reports the error).
    struct Payload(Vec<u8>);

    impl Serialize for Payload {
        fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            s.serialize_bytes(&self.0)
        }
    }

    impl<'de> Deserialize<'de> for Payload {
        fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
            d.deserialize_bytes(PayloadVisitor)
        }
    }

    struct PayloadVisitor;

    impl<'de> Visitor<'de> for PayloadVisitor {
        type Value = Payload;

        fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("at most 8 data bytes")
        }

        fn visit_bytes<E: de::Error>(self, v: &[u8]) -> Result<Payload, E> {
            Ok(Payload(v.to_vec()))
        }

        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Payload, A::Error> {
            let mut out = Vec::with_capacity(8);
            while let Some(b) = seq.next_element::<u8>()? {
                if out.len() > 8 {
                    return Err(de::Error::invalid_length(out.len() + 1, &self));
                }
                out.push(b);
            }
            Ok(Payload(out))
        }
    }
}

impl schemars::JsonSchema for CanId {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "CanId".into()
    }
    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({
            "type": "integer",
            "minimum": 0,
            "maximum": 0x7ff,
            "description": "an 11-bit CAN identifier"
        })
    }
}

impl schemars::JsonSchema for CanFrame {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "CanFrame".into()
    }
    /// `{"id": <u16>, "data": <0..=8 bytes>}`; the data is a CBOR byte string, which JSON
    /// (RFC 8949 §6.1) writes as base64url.
    fn json_schema(generator: &mut schemars::SchemaGenerator) -> schemars::Schema {
        let id = generator.subschema_for::<CanId>();
        schemars::json_schema!({
            "type": "object",
            "properties": {
                "id": id,
                "data": {
                    "type": "string",
                    "contentEncoding": "base64url",
                    "description": "0 to 8 data bytes (a CBOR byte string)"
                }
            },
            "required": ["id", "data"]
        })
    }
}

//! The CBOR codec: one function to encode a message, one to decode and check it, and the
//! receive-side checks that need the receiver's clock or memory ([`freshness`],
//! [`SeqTracker`]).
//!
//! Encoding is serde's default shape through `cbor4ii`: a struct is a map keyed by its Rust
//! field names, an enum without data is its (snake_case) name as a text string, `Option` is
//! the value or `null`, floats are 64-bit. `docs/PROTOCOL.md` spells it out for other
//! languages.
//!
//! [`decode`] checks, in this order, each with its own [`DecodeError`]:
//! 1. size: more than [`MAX_PAYLOAD_BYTES`] is refused before any parsing;
//! 2. schema: only `header.schema` is read first, so a payload of another version is
//!    reported as such even if the rest would not parse for this one;
//! 3. shape: the full message, with no trailing bytes;
//! 4. values: [`Message::validate`].

mod error;
mod freshness;
mod sequence;

use cbor4ii::core::dec::Read;
use cbor4ii::core::utils::SliceReader;
use serde::de::{self, Deserializer as _, IgnoredAny, MapAccess, Visitor};

use crate::header::{Header, SCHEMA_VERSION};
use crate::msg::Message;

pub use error::{DecodeError, EncodeError};
pub use freshness::{Freshness, freshness};
pub use sequence::{SeqTracker, SeqVerdict};

/// Largest payload accepted or produced, bytes (64 KiB).
pub const MAX_PAYLOAD_BYTES: usize = 64 * 1024;

/// Validates and encodes `msg` as CBOR.
pub fn encode<M: Message>(msg: &M) -> Result<Vec<u8>, EncodeError> {
    msg.validate()?;
    // One allocation per message: every hot message fits 1 KiB (a base state is ~600
    // bytes), so the buffer is not regrown while the message is written.
    let bytes = cbor4ii::serde::to_vec(Vec::with_capacity(1024), msg)
        .map_err(|e| EncodeError::Cbor(e.to_string()))?;
    if bytes.len() > MAX_PAYLOAD_BYTES {
        return Err(EncodeError::TooLarge {
            len: bytes.len(),
            max: MAX_PAYLOAD_BYTES,
        });
    }
    Ok(bytes)
}

/// Decodes and checks a message of type `M` (see the module docs for the order of checks).
///
/// ```
/// use handguide_protocol::codec::{DecodeError, decode, encode};
/// use handguide_protocol::msg::{CmdSource, CmdVel};
/// use handguide_protocol::{Header, NodeName};
///
/// let mut cmd = CmdVel {
///     header: Header::new(NodeName::new("guide").unwrap(), 0, 1_000),
///     source: CmdSource::Guide,
///     x_mps: 0.3,
///     y_mps: 0.0,
///     yaw_radps: 0.1,
/// };
/// let bytes = encode(&cmd).unwrap();
/// assert_eq!(decode::<CmdVel>(&bytes).unwrap(), cmd);
///
/// // A NaN never leaves a node, and never enters one.
/// cmd.x_mps = f64::NAN;
/// assert!(encode(&cmd).is_err());
/// assert!(matches!(decode::<CmdVel>(&[0xff; 3]), Err(DecodeError::Malformed(_))));
/// ```
pub fn decode<M: Message>(bytes: &[u8]) -> Result<M, DecodeError> {
    check_size(bytes)?;
    check_schema(bytes)?;
    let msg: M = from_slice_exact(bytes)?;
    msg.validate()?;
    Ok(msg)
}

/// Decodes only the header of any message (size and schema checked), for routing,
/// logging or freshness checks before the type is known.
pub fn decode_header(bytes: &[u8]) -> Result<Header, DecodeError> {
    #[derive(serde::Deserialize)]
    struct Envelope {
        header: Header,
    }
    check_size(bytes)?;
    check_schema(bytes)?;
    let env: Envelope = cbor4ii::serde::from_slice(bytes).map_err(malformed)?;
    Ok(env.header)
}

/// The schema version of a payload, reading as little as possible: the top-level map up to
/// the `header` key, and the header map up to its `schema` key.
pub fn peek_schema(bytes: &[u8]) -> Result<u16, DecodeError> {
    check_size(bytes)?;
    let mut de = cbor4ii::serde::Deserializer::new(SliceReader::new(bytes));
    (&mut de)
        .deserialize_map(FindKey {
            key: "header",
            then: FindKey {
                key: "schema",
                then: TakeU16,
            },
        })
        .map_err(malformed)
}

fn check_size(bytes: &[u8]) -> Result<(), DecodeError> {
    if bytes.len() > MAX_PAYLOAD_BYTES {
        Err(DecodeError::TooLarge {
            len: bytes.len(),
            max: MAX_PAYLOAD_BYTES,
        })
    } else {
        Ok(())
    }
}

fn check_schema(bytes: &[u8]) -> Result<(), DecodeError> {
    match peek_schema(bytes)? {
        SCHEMA_VERSION => Ok(()),
        found => Err(DecodeError::UnknownSchema { found }),
    }
}

fn malformed(e: impl std::fmt::Display) -> DecodeError {
    DecodeError::Malformed(e.to_string())
}

/// Deserialises `bytes` as one `T` and refuses anything after it.
fn from_slice_exact<T: de::DeserializeOwned>(bytes: &[u8]) -> Result<T, DecodeError> {
    let mut de = cbor4ii::serde::Deserializer::new(SliceReader::new(bytes));
    let value = T::deserialize(&mut de).map_err(malformed)?;
    let mut rest = de.into_inner();
    match rest.fill(1) {
        Ok(r) if r.as_ref().is_empty() => Ok(value),
        _ => Err(DecodeError::Malformed(
            "trailing bytes after the message".into(),
        )),
    }
}

/// A map visitor that skips entries until `key`, hands its value to `then` and stops there,
/// leaving the rest of the map unread.
struct FindKey<V> {
    key: &'static str,
    then: V,
}

impl<'de, V> Visitor<'de> for FindKey<V>
where
    V: Visitor<'de, Value = u16>,
{
    type Value = u16;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "a map with a `{}` entry", self.key)
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<u16, A::Error> {
        while let Some(found) = map.next_key_seed(KeyIs(self.key))? {
            if found {
                return map.next_value_seed(Seed(self.then));
            }
            map.next_value::<IgnoredAny>()?;
        }
        Err(de::Error::missing_field(self.key))
    }
}

/// Reads a text map key and says whether it is the one wanted, without allocating a
/// `String` for it (every decode peeks at two keys).
struct KeyIs(&'static str);

impl<'de> de::DeserializeSeed<'de> for KeyIs {
    type Value = bool;

    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<bool, D::Error> {
        d.deserialize_str(self)
    }
}

impl<'de> Visitor<'de> for KeyIs {
    type Value = bool;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("a text map key")
    }

    fn visit_str<E: de::Error>(self, v: &str) -> Result<bool, E> {
        Ok(v == self.0)
    }
}

/// Accepts an unsigned integer that fits `u16`.
struct TakeU16;

impl<'de> Visitor<'de> for TakeU16 {
    type Value = u16;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("a schema version (u16)")
    }

    fn visit_u64<E: de::Error>(self, v: u64) -> Result<u16, E> {
        u16::try_from(v).map_err(|_| E::invalid_value(de::Unexpected::Unsigned(v), &self))
    }
}

/// Adapts a visitor into a seed, so a map value can be read with it.
struct Seed<V>(V);

impl<'de, V> de::DeserializeSeed<'de> for Seed<V>
where
    V: Visitor<'de, Value = u16>,
{
    type Value = u16;

    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<u16, D::Error> {
        d.deserialize_any(self.0)
    }
}

#[cfg(test)]
mod fuzz;
#[cfg(test)]
mod tests;

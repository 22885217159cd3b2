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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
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

    /// The identifier.
    pub fn id(&self) -> CanId {
        self.id
    }

    /// The data bytes (length 0 to 8).
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }
}

//! What every per-node frame layout shares: the [`DeviceFrame`] trait (id, length and
//! function checks in one place) and the status byte of the actuator modules.

use super::id::{FunctionCode, NodeId, can_id, split_id};
use super::{CanFrame, CanLayoutError};

/// A frame layout addressed to, or sent by, one node: id `function << 7 | node`, exactly
/// `LEN` data bytes.
///
/// ```
/// use handguide_protocol::can::{CanLayoutError, DeviceFrame, NodeId, WheelCommand};
///
/// let node = NodeId::new(9).unwrap();
/// let cmd = WheelCommand { steer_rad: 0.1, drive_mps: -0.45, enable: true };
/// let frame = cmd.encode(node).unwrap();
/// assert_eq!(frame.id().raw(), 0x109);
/// assert_eq!(frame.data(), &[0xE8, 0x03, 0x6C, 0xEE, 0x01]);
/// let (from, back) = WheelCommand::decode(&frame).unwrap();
/// assert_eq!((from, back.enable), (node, true));
///
/// // Too fast for the field: refused, never saturated.
/// let fast = WheelCommand { drive_mps: 5.0, ..cmd };
/// assert!(matches!(fast.encode(node), Err(CanLayoutError::OutOfRange { .. })));
/// ```
pub trait DeviceFrame: Sized {
    /// The function code in the id.
    const FUNCTION: FunctionCode;
    /// Data length, bytes.
    const LEN: usize;

    /// Writes the payload into `out` (exactly `LEN` bytes), checking every value.
    fn write_payload(&self, out: &mut [u8]) -> Result<(), CanLayoutError>;

    /// Reads a payload of exactly `LEN` bytes.
    fn read_payload(data: &[u8]) -> Result<Self, CanLayoutError>;

    /// The frame carrying `self` for `node`. Refuses non-finite and out-of-range values.
    fn encode(&self, node: NodeId) -> Result<CanFrame, CanLayoutError> {
        let mut buf = [0u8; 8];
        let payload = buf
            .get_mut(..Self::LEN)
            .ok_or(CanLayoutError::WrongLength {
                expected: Self::LEN,
                found: 8,
            })?;
        self.write_payload(payload)?;
        CanFrame::new(can_id(Self::FUNCTION, node), payload).map_err(|_| {
            CanLayoutError::WrongLength {
                expected: Self::LEN,
                found: 8,
            }
        })
    }

    /// Reads `frame`: checks the function code, node id and length, then the payload.
    fn decode(frame: &CanFrame) -> Result<(NodeId, Self), CanLayoutError> {
        let (function, node) = split_id(frame.id());
        if function != Self::FUNCTION as u8 {
            return Err(CanLayoutError::WrongFunction {
                expected: Self::FUNCTION,
                found: function,
            });
        }
        let node = NodeId::new(node)?;
        let data = frame.data();
        if data.len() != Self::LEN {
            return Err(CanLayoutError::WrongLength {
                expected: Self::LEN,
                found: data.len(),
            });
        }
        Ok((node, Self::read_payload(data)?))
    }
}

/// Status byte of a joint or wheel module. Bits 4 to 7 are reserved and must be zero.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct DeviceStatus {
    /// Bit 0: the power stage is enabled and following commands.
    pub enabled: bool,
    /// Bit 1: the module is in fault (its heartbeat says which).
    pub fault: bool,
    /// Bit 2: at a position limit or saturating its actuator.
    pub limited: bool,
    /// Bit 3: no fresh command within the module's timeout; it went to its safe state (zero
    /// torque, zero drive speed, steering held).
    pub command_timeout: bool,
}

impl DeviceStatus {
    const RESERVED: u8 = 0xF0;

    /// The status byte.
    pub fn to_byte(self) -> u8 {
        u8::from(self.enabled)
            | u8::from(self.fault) << 1
            | u8::from(self.limited) << 2
            | u8::from(self.command_timeout) << 3
    }

    /// Reads a status byte, refusing reserved bits.
    pub fn from_byte(b: u8) -> Result<Self, CanLayoutError> {
        if b & Self::RESERVED != 0 {
            return Err(CanLayoutError::ReservedBits {
                field: "status",
                bits: b & Self::RESERVED,
            });
        }
        Ok(DeviceStatus {
            enabled: b & 1 != 0,
            fault: b & 2 != 0,
            limited: b & 4 != 0,
            command_timeout: b & 8 != 0,
        })
    }
}

/// The command flag byte: bit 0 = enable; bits 1 to 7 reserved, zero.
pub(crate) fn enable_to_byte(enable: bool) -> u8 {
    u8::from(enable)
}

/// Reads a command flag byte.
pub(crate) fn enable_from_byte(b: u8) -> Result<bool, CanLayoutError> {
    if b & 0xFE != 0 {
        Err(CanLayoutError::ReservedBits {
            field: "flags",
            bits: b & 0xFE,
        })
    } else {
        Ok(b & 1 != 0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_bits() {
        for b in 0..16u8 {
            assert_eq!(DeviceStatus::from_byte(b).unwrap().to_byte(), b);
        }
        for b in 16..=255u8 {
            assert!(DeviceStatus::from_byte(b).is_err());
        }
        assert_eq!(enable_from_byte(1), Ok(true));
        assert_eq!(enable_from_byte(0), Ok(false));
        assert!(enable_from_byte(2).is_err());
    }
}

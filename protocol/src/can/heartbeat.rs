//! Heartbeats: every device and every host sends one at 10 Hz, so each side detects a
//! silent peer. A device that misses the hosts' heartbeats for its timeout goes to its safe
//! state; a host that misses a device's stops using it and reports it.

use super::CanLayoutError;
use super::id::FunctionCode;
use super::layout::DeviceFrame;

/// Nominal heartbeat rate, Hz.
pub const HEARTBEAT_RATE_HZ: f64 = 10.0;
/// Silence after which a peer is declared lost: three missed heartbeats, ns.
pub const HEARTBEAT_TIMEOUT_NS: u64 = 300_000_000;

/// What a node is doing (byte 0 of a heartbeat).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum NodeState {
    /// Starting up; not yet following commands. Code 0.
    #[default]
    Boot = 0,
    /// Following commands. Code 1.
    Operational = 1,
    /// Stopped by a node command or the e-stop: power stages off, steering held. Code 2.
    Stopped = 2,
    /// Stopped by a fault; needs a reset. Code 3.
    Fault = 3,
}

impl NodeState {
    fn from_byte(b: u8) -> Result<Self, CanLayoutError> {
        Ok(match b {
            0 => NodeState::Boot,
            1 => NodeState::Operational,
            2 => NodeState::Stopped,
            3 => NodeState::Fault,
            value => {
                return Err(CanLayoutError::UnknownCode {
                    field: "state",
                    value,
                });
            }
        })
    }
}

/// Why a node is in fault (byte 1 of a heartbeat); `None` otherwise.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
#[repr(u8)]
pub enum FaultCode {
    /// No fault. Code 0.
    #[default]
    None = 0,
    /// No command within the command timeout. Code 1.
    CommandTimeout = 1,
    /// No host heartbeat within [`HEARTBEAT_TIMEOUT_NS`]. Code 2.
    HostSilent = 2,
    /// Motor over-current. Code 3.
    OverCurrent = 3,
    /// Over-temperature. Code 4.
    OverTemperature = 4,
    /// Supply under-voltage. Code 5.
    UnderVoltage = 5,
    /// Position sensor failure. Code 6.
    EncoderError = 6,
    /// Too many CAN errors (error-passive or recovered from bus-off). Code 7.
    BusError = 7,
    /// Stopped by the emergency stop. Code 8.
    EStop = 8,
    /// Any other internal error. Code 9.
    Internal = 9,
}

impl FaultCode {
    const ALL: [FaultCode; 10] = [
        FaultCode::None,
        FaultCode::CommandTimeout,
        FaultCode::HostSilent,
        FaultCode::OverCurrent,
        FaultCode::OverTemperature,
        FaultCode::UnderVoltage,
        FaultCode::EncoderError,
        FaultCode::BusError,
        FaultCode::EStop,
        FaultCode::Internal,
    ];

    fn from_byte(b: u8) -> Result<Self, CanLayoutError> {
        FaultCode::ALL
            .into_iter()
            .find(|f| *f as u8 == b)
            .ok_or(CanLayoutError::UnknownCode {
                field: "fault",
                value: b,
            })
    }
}

/// Any node → everyone, 3 bytes: `state | fault | counter`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Heartbeat {
    /// The sender's state.
    pub state: NodeState,
    /// The sender's fault, [`FaultCode::None`] unless `state` is `Fault`.
    pub fault: FaultCode,
    /// +1 (wrapping) per heartbeat: a receiver that sees it stuck knows the sender's
    /// firmware hangs even though its CAN controller still retransmits.
    pub counter: u8,
}

impl DeviceFrame for Heartbeat {
    const FUNCTION: FunctionCode = FunctionCode::Heartbeat;
    const LEN: usize = 3;

    fn write_payload(&self, out: &mut [u8]) -> Result<(), CanLayoutError> {
        out[0] = self.state as u8;
        out[1] = self.fault as u8;
        out[2] = self.counter;
        Ok(())
    }

    fn read_payload(d: &[u8]) -> Result<Self, CanLayoutError> {
        Ok(Heartbeat {
            state: NodeState::from_byte(d[0])?,
            fault: FaultCode::from_byte(d[1])?,
            counter: d[2],
        })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    #[test]
    fn every_code_reads_back() {
        for f in FaultCode::ALL {
            assert_eq!(FaultCode::from_byte(f as u8), Ok(f));
        }
        assert!(FaultCode::from_byte(10).is_err());
        for s in [
            NodeState::Boot,
            NodeState::Operational,
            NodeState::Stopped,
            NodeState::Fault,
        ] {
            assert_eq!(NodeState::from_byte(s as u8), Ok(s));
        }
        assert!(NodeState::from_byte(4).is_err());
    }
}

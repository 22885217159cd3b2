//! The IRL-1 CAN identifier map: `id = function << 7 | node` (CANopen-like).
//!
//! Lower ids win arbitration, so the function code is the priority. The order, highest
//! priority first, and why:
//!
//! | code | function | id range | from → to |
//! |---|---|---|---|
//! | 0 | [`NodeCommand`](FunctionCode::NodeCommand) (stop/start/reset) | `0x000` | host → all |
//! | 2 | [`WheelCommand`](FunctionCode::WheelCommand) | `0x101..=0x13F` | base host → wheel |
//! | 3 | [`JointCommand`](FunctionCode::JointCommand) | `0x181..=0x1BF` | torso host → joint |
//! | 4 | [`WheelFeedback`](FunctionCode::WheelFeedback) | `0x201..=0x23F` | wheel → base host |
//! | 5 | [`JointFeedback`](FunctionCode::JointFeedback) | `0x281..=0x2BF` | joint → torso host |
//! | 6 | [`JointGains`](FunctionCode::JointGains) | `0x301..=0x33F` | torso host → joint |
//! | 14 | [`Heartbeat`](FunctionCode::Heartbeat) | `0x701..=0x73F` | everyone |
//!
//! - The emergency stop is the one frame that must never wait: id `0x000` beats everything.
//! - Commands beat feedback: under contention a late command is a safety problem (a stop
//!   that does not arrive), a late measurement only a control-quality one. Wheel commands
//!   beat joint commands because the base moves 85 kg and the arms are compliant.
//! - Gains change rarely and tolerate delay.
//! - Heartbeats go last, as in CANopen. Their deadline (a few periods of 100 ms) is long, and
//!   at ≤ 70 % load every frame gets through; if a babbling node ever starved them, the
//!   silence detection would trip and stop the robot, which is the safe outcome.
//! - Codes 1, 7 to 13 and 15 are unassigned (1 is kept for a future SYNC/time frame).
//!
//! Node ids are 1..=63: the devices' ids come from the robot description (IRL-1: arm joints
//! 1..=8, wheel modules 9..=12); the hosts use [`TORSO_HOST`] and [`BASE_HOST`].

use super::{CanId, CanLayoutError};

/// The 4-bit function code in the top of an identifier. Lower is higher priority.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum FunctionCode {
    /// Broadcast node control (e-stop), id `0x000`.
    NodeCommand = 0,
    /// Steer angle and drive speed setpoints for a wheel module.
    WheelCommand = 2,
    /// Torque setpoint for an arm joint module.
    JointCommand = 3,
    /// Measured steer, drive and steer torque of a wheel module.
    WheelFeedback = 4,
    /// Measured position, velocity and torque of an arm joint module.
    JointFeedback = 5,
    /// Local impedance gains and reference of an arm joint module.
    JointGains = 6,
    /// Liveness and state of a device or host.
    Heartbeat = 14,
}

impl FunctionCode {
    /// Every assigned code, in priority order.
    pub const ALL: [FunctionCode; 7] = [
        FunctionCode::NodeCommand,
        FunctionCode::WheelCommand,
        FunctionCode::JointCommand,
        FunctionCode::WheelFeedback,
        FunctionCode::JointFeedback,
        FunctionCode::JointGains,
        FunctionCode::Heartbeat,
    ];

    /// The code of a raw 4-bit value.
    pub fn from_code(code: u8) -> Result<Self, CanLayoutError> {
        FunctionCode::ALL
            .into_iter()
            .find(|f| *f as u8 == code)
            .ok_or(CanLayoutError::UnknownFunction(code))
    }
}

/// A device or host node id, 1..=63.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct NodeId(u8);

impl NodeId {
    /// The largest node id.
    pub const MAX: u8 = 63;

    /// A node id, refused outside 1..=63.
    pub const fn new(id: u8) -> Result<Self, CanLayoutError> {
        if id >= 1 && id <= Self::MAX {
            Ok(NodeId(id))
        } else {
            Err(CanLayoutError::BadNode(id))
        }
    }

    /// The raw id.
    pub const fn get(self) -> u8 {
        self.0
    }
}

/// The torso computer's node id (sends joint commands and gains, and a heartbeat).
pub const TORSO_HOST: NodeId = NodeId(62);
/// The base computer's node id (sends wheel commands, and a heartbeat).
pub const BASE_HOST: NodeId = NodeId(63);

/// The identifier for `function` addressed to or sent by `node`.
pub fn can_id(function: FunctionCode, node: NodeId) -> CanId {
    // Both parts are range-checked types: at most 14 << 7 | 63 = 0x73F, so the mask never
    // changes the value.
    CanId::masked(u16::from(function as u8) << 7 | u16::from(node.get()))
}

/// The raw function code and node parts of an identifier.
pub fn split_id(id: CanId) -> (u8, u8) {
    ((id.raw() >> 7) as u8, (id.raw() & 0x7F) as u8)
}

/// The identifier of the broadcast [`NodeCommand`](FunctionCode::NodeCommand) frame.
pub const NODE_COMMAND_ID: CanId = CanId::masked(0);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_compose_and_split() {
        let n = NodeId::new(9).unwrap();
        let id = can_id(FunctionCode::WheelCommand, n);
        assert_eq!(id.raw(), 0x109);
        assert_eq!(split_id(id), (2, 9));
        assert_eq!(can_id(FunctionCode::Heartbeat, BASE_HOST).raw(), 0x73F);
        assert_eq!(NODE_COMMAND_ID.raw(), 0);
    }

    #[test]
    fn priority_follows_function_order() {
        let n = NodeId::new(1).unwrap();
        let m = NodeId::new(NodeId::MAX).unwrap();
        for w in FunctionCode::ALL.windows(2) {
            // Any node of a higher-priority function beats any node of a lower one.
            assert!(can_id(w[0], m) < can_id(w[1], n), "{w:?}");
        }
        assert!(NODE_COMMAND_ID < can_id(FunctionCode::WheelCommand, n));
    }

    #[test]
    fn node_and_function_ranges() {
        assert!(NodeId::new(0).is_err());
        assert!(NodeId::new(64).is_err());
        assert_eq!(NodeId::new(63).unwrap().get(), 63);
        for code in 0..16u8 {
            let assigned = FunctionCode::ALL.iter().any(|f| *f as u8 == code);
            assert_eq!(FunctionCode::from_code(code).is_ok(), assigned, "{code}");
        }
    }
}

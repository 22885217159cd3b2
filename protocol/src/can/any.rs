//! Decoding a frame of any IRL-1 layout, for receivers that dispatch on what arrives (the
//! hosts, the device emulators, the bus monitor).

use super::heartbeat::Heartbeat;
use super::id::{FunctionCode, NodeId, split_id};
use super::joint::{JointCommand, JointFeedback, JointGains};
use super::layout::DeviceFrame;
use super::node_command::NodeCommand;
use super::wheel::{WheelCommand, WheelFeedback};
use super::{CanFrame, CanLayoutError};

/// A decoded IRL-1 frame, with the node its id names.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AnyFrame {
    /// Broadcast node control.
    NodeCommand(NodeCommand),
    /// Setpoints for wheel module `NodeId`.
    WheelCommand(NodeId, WheelCommand),
    /// Torque setpoint for joint module `NodeId`.
    JointCommand(NodeId, JointCommand),
    /// Measurements from wheel module `NodeId`.
    WheelFeedback(NodeId, WheelFeedback),
    /// Measurements from joint module `NodeId`.
    JointFeedback(NodeId, JointFeedback),
    /// Impedance gains for joint module `NodeId`.
    JointGains(NodeId, JointGains),
    /// Heartbeat of node `NodeId`.
    Heartbeat(NodeId, Heartbeat),
}

/// Decodes `frame` by its function code; every malformed frame is a typed error.
pub fn decode_any(frame: &CanFrame) -> Result<AnyFrame, CanLayoutError> {
    let (code, _) = split_id(frame.id());
    Ok(match FunctionCode::from_code(code)? {
        FunctionCode::NodeCommand => AnyFrame::NodeCommand(NodeCommand::decode(frame)?),
        FunctionCode::WheelCommand => {
            let (n, m) = WheelCommand::decode(frame)?;
            AnyFrame::WheelCommand(n, m)
        }
        FunctionCode::JointCommand => {
            let (n, m) = JointCommand::decode(frame)?;
            AnyFrame::JointCommand(n, m)
        }
        FunctionCode::WheelFeedback => {
            let (n, m) = WheelFeedback::decode(frame)?;
            AnyFrame::WheelFeedback(n, m)
        }
        FunctionCode::JointFeedback => {
            let (n, m) = JointFeedback::decode(frame)?;
            AnyFrame::JointFeedback(n, m)
        }
        FunctionCode::JointGains => {
            let (n, m) = JointGains::decode(frame)?;
            AnyFrame::JointGains(n, m)
        }
        FunctionCode::Heartbeat => {
            let (n, m) = Heartbeat::decode(frame)?;
            AnyFrame::Heartbeat(n, m)
        }
    })
}

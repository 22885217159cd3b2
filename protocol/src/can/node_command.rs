//! The broadcast node-control frame, id `0x000` (highest priority): the CAN side of the
//! emergency stop, and the start/reset commands that follow it.

use super::id::{NODE_COMMAND_ID, NodeId, split_id};
use super::{CanFrame, CanLayoutError};

/// What a [`NodeCommand`] asks of its target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum NodeAction {
    /// Enter `Operational` (from `Boot` or `Stopped`). Code 1.
    Start = 1,
    /// Enter `Stopped` now: zero torque and drive speed, steering held. Code 2. The
    /// emergency stop sends this to all nodes and repeats it while latched.
    Stop = 2,
    /// Clear a fault: `Fault` → `Stopped`. Code 3.
    ResetFault = 3,
}

/// Host → one node or all, 2 bytes: `action | target` (target 0 = every node).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct NodeCommand {
    /// The command.
    pub action: NodeAction,
    /// The node it is for; `None` for all of them.
    pub target: Option<NodeId>,
}

impl NodeCommand {
    /// Data length, bytes.
    pub const LEN: usize = 2;

    /// The frame (infallible: every field is a checked type).
    pub fn encode(&self) -> CanFrame {
        let target = self.target.map_or(0, NodeId::get);
        CanFrame::from_array(NODE_COMMAND_ID, [self.action as u8, target])
    }

    /// Reads a node-control frame: id `0x000`, two bytes, known action, target 0..=63.
    pub fn decode(frame: &CanFrame) -> Result<Self, CanLayoutError> {
        let (function, _) = split_id(frame.id());
        if frame.id() != NODE_COMMAND_ID {
            return Err(CanLayoutError::WrongFunction {
                expected: super::FunctionCode::NodeCommand,
                found: function,
            });
        }
        let d = frame.data();
        if d.len() != Self::LEN {
            return Err(CanLayoutError::WrongLength {
                expected: Self::LEN,
                found: d.len(),
            });
        }
        let action = match d[0] {
            1 => NodeAction::Start,
            2 => NodeAction::Stop,
            3 => NodeAction::ResetFault,
            value => {
                return Err(CanLayoutError::UnknownCode {
                    field: "action",
                    value,
                });
            }
        };
        let target = match d[1] {
            0 => None,
            n => Some(NodeId::new(n)?),
        };
        Ok(NodeCommand { action, target })
    }

    /// Whether this command applies to `node`.
    pub fn applies_to(&self, node: NodeId) -> bool {
        self.target.is_none_or(|t| t == node)
    }
}

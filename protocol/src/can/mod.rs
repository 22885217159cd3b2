//! CAN: the classic frame type shared by every backend, bit timing, and the frame layouts of
//! IRL-1's joint and wheel modules with the bus schedule they add up to.
//!
//! - [`id`]: the identifier map (`function << 7 | node`) and its priority order.
//! - [`fixed`]: fixed-point scaling of physical values; never saturates.
//! - [`joint`], [`wheel`], [`heartbeat`], [`node_command`]: the layouts.
//! - [`any`]: decode whatever arrives.
//! - [`schedule`]: frames per second and worst-case load at a given exchange rate.

pub mod any;
mod error;
pub mod fixed;
mod frame;
pub mod heartbeat;
pub mod id;
pub mod joint;
pub mod layout;
pub mod node_command;
pub mod schedule;
pub mod timing;
pub mod wheel;

pub use any::{AnyFrame, decode_any};
pub use error::CanLayoutError;
pub use frame::{CanFrame, CanFrameError, CanId};
pub use heartbeat::{FaultCode, Heartbeat, NodeState};
pub use id::{BASE_HOST, FunctionCode, NodeId, TORSO_HOST};
pub use joint::{JointCommand, JointFeedback, JointGains};
pub use layout::{DeviceFrame, DeviceStatus};
pub use node_command::{NodeAction, NodeCommand};
pub use wheel::{WheelCommand, WheelFeedback};

#[cfg(test)]
mod tests;

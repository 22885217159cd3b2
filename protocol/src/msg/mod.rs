//! Every message handguide publishes on Zenoh (docs/DESIGN.md §3), one file per concept.
//!
//! All values are SI with the unit in the field name; frames are named where they matter
//! (`force_base_n` is in `{B}`). Every message starts with a [`Header`] and implements
//! [`Message`], whose `validate` enforces the wire bounds of [`bounds`]. The
//! [`codec`](crate::codec) calls `validate` on both encode and decode, so a value that fails
//! it never leaves or enters a node.

mod base_state;
pub mod bounds;
mod can_tunnel;
mod cmd_vel;
pub mod diag;
mod estop;
mod geometry;
mod joint_state;
mod param;
pub mod schema;
mod sim;
mod wrench;

#[cfg(test)]
pub(crate) mod arbitrary;

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::header::Header;
use crate::validate::ValidationError;

pub use crate::robot::ArmSide;
pub use base_state::{
    BaseState, OdometryStatus, SteeringMode, WheelFaultKind, WheelFaultState, WheelState, Wheels,
};
pub use can_tunnel::{CanFrames, StampedCanFrame};
pub use cmd_vel::{CmdSource, CmdVel, UnknownSource};
pub use diag::{Counter, Diagnostics, Gauge};
pub use estop::{EStop, EStopAction};
pub use geometry::{Pose2, Twist2};
pub use joint_state::{JointState, JointValues, joint_values};
pub use param::{ParamReply, ParamSet, ParamValue};
pub use sim::{InputEvent, Sided, SimClock, SimGamepad, SimTickDone, SimTruth, WallSegment};
pub use wrench::{ArmWrench, EstimatorMode};

/// A message type of the wire contract.
pub trait Message: Serialize + DeserializeOwned {
    /// Short stable name of the message type (`"cmd_vel"`), for logs and diagnostics.
    const KIND: &'static str;

    /// The envelope.
    fn header(&self) -> &Header;

    /// The envelope, to stamp before sending.
    fn header_mut(&mut self) -> &mut Header;

    /// Checks the schema version, every float (finite, within [`bounds`]), list lengths and
    /// string lengths. Names the first offending field.
    fn validate(&self) -> Result<(), ValidationError>;
}

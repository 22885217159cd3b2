//! `<ns>/base/state`: odometry, wheel states and the steering state machine of the base.

use serde::{Deserialize, Serialize};

use super::geometry::{Pose2, Twist2};
use super::{CmdSource, Message, bounds};
use crate::header::Header;
use crate::validate::{ValidationError, check, check_len};

/// What the base's steering state machine is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum SteeringMode {
    /// Following the commanded twist. Wire: `"driving"`.
    Driving,
    /// Slowing to a stop before a reorientation. Wire: `"decelerating"`.
    Decelerating,
    /// Stopped, turning wheels to new headings (a "reorientation stop"). Wire: `"reorienting"`.
    Reorienting,
    /// No command (or a zero one): wheels at zero speed, headings kept. Wire: `"stopped"`.
    Stopped,
    /// The latched emergency stop is engaged. Wire: `"estopped"`.
    #[serde(rename = "estopped")]
    EStopped,
}

/// Whether the base's odometry is being integrated (docs/PROTOCOL.md §4.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum OdometryStatus {
    /// Integrated this step from fresh feedback of every wheel. Wire: `"tracking"`.
    Tracking,
    /// Held: some wheel's latest feedback is older than the base's odometry age limit, so
    /// the pose is frozen at its last integrated value and the twist reads zero.
    /// Wire: `"stale"`.
    Stale,
    /// No complete feedback yet (not every wheel has been heard since the node started):
    /// the pose is the start pose. Wire: `"no_feedback"`.
    NoFeedback,
}

/// What latched the base's wheel-module stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum WheelFaultKind {
    /// A module heard before fell silent for longer than the wheel timeout. Wire: `"silent"`.
    Silent,
    /// A module was never heard from within the wheel timeout of the node's start (not
    /// latched: it clears when the module is heard). Wire: `"missing"`.
    Missing,
    /// The base's own CAN controller went bus-off. Wire: `"bus_off"`.
    BusOff,
    /// A module reported a fault of its own (not one the host caused); latched until an
    /// e-stop reset, which resets the module. Wire: `"module"`.
    Module,
}

/// A latched wheel-module stop, as the base reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
pub struct WheelFaultState {
    /// What happened.
    pub kind: WheelFaultKind,
    /// The module's CAN node id (1..=127), for `silent`, `missing` and `module`.
    pub can_node: Option<u8>,
}

impl WheelFaultState {
    /// Checks the node id.
    pub fn validate(&self) -> Result<(), ValidationError> {
        match self.can_node {
            Some(n) if !(1..=127).contains(&n) => Err(ValidationError::Invalid {
                field: "can_node".into(),
                reason: format!("{n} is outside 1..=127"),
            }),
            _ => Ok(()),
        }
    }
}

/// One [`WheelState`] per wheel module, at most [`bounds::MAX_WHEELS`], held inline (a base
/// state is made and decoded without touching the heap). On the wire a plain CBOR array; a
/// longer one is refused while decoding.
pub type Wheels = arrayvec::ArrayVec<WheelState, { bounds::MAX_WHEELS }>;

/// One steerable, drivable wheel module.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
pub struct WheelState {
    /// Measured steer angle, rad.
    pub steer_rad: f64,
    /// Measured ground speed of the contact point along the rolling direction, m/s.
    pub speed_mps: f64,
    /// Commanded steer angle, rad.
    pub steer_cmd_rad: f64,
    /// Commanded ground speed, m/s.
    pub speed_cmd_mps: f64,
}

impl WheelState {
    /// Checks the fields against [`bounds`].
    pub fn validate(&self) -> Result<(), ValidationError> {
        check("steer_rad", self.steer_rad, bounds::ANGLE_RAD)?;
        check("speed_mps", self.speed_mps, bounds::LINEAR_SPEED_MPS)?;
        check("steer_cmd_rad", self.steer_cmd_rad, bounds::ANGLE_RAD)?;
        check(
            "speed_cmd_mps",
            self.speed_cmd_mps,
            bounds::LINEAR_SPEED_MPS,
        )
    }
}

/// The state of the base, published by the base node at its control rate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct BaseState {
    /// Envelope.
    pub header: Header,
    /// Odometry pose of `{B}` in the odometry frame (origin where the node started).
    pub pose: Pose2,
    /// Measured twist of `{B}`, in `{B}`.
    pub twist: Twist2,
    /// The wheel modules, in robot-description order (IRL-1: front_left, rear_left,
    /// rear_right, front_right).
    pub wheels: Wheels,
    /// Steering state machine.
    pub mode: SteeringMode,
    /// Reorientation stops since the node started.
    pub reorientation_count: u32,
    /// The command source currently obeyed, if any.
    pub active_source: Option<CmdSource>,
    /// Whether the emergency stop is latched (until an explicit reset).
    pub estop_latched: bool,
    /// Whether the odometry (`pose`, `twist`) is being integrated. Absent (null) from
    /// senders that predate the field: then unknown.
    #[serde(default)]
    pub odometry: Option<OdometryStatus>,
    /// The latched wheel-module stop (every command is ignored until an e-stop reset clears
    /// it), or a module never heard since the start (nothing is driven until it is heard;
    /// not latched), if any.
    #[serde(default)]
    pub wheel_fault: Option<WheelFaultState>,
}

impl Message for BaseState {
    const KIND: &'static str = "base_state";

    fn header(&self) -> &Header {
        &self.header
    }

    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        self.pose.validate().map_err(|e| e.within("pose"))?;
        self.twist.validate().map_err(|e| e.within("twist"))?;
        check_len("wheels", self.wheels.len(), 1, bounds::MAX_WHEELS)?;
        for (i, w) in self.wheels.iter().enumerate() {
            w.validate()
                .map_err(|e| e.within(&format!("wheels[{i}]")))?;
        }
        if let Some(f) = &self.wheel_fault {
            f.validate().map_err(|e| e.within("wheel_fault"))?;
        }
        Ok(())
    }
}

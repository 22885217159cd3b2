//! Wire bounds: the largest values a message may carry. They are generous (a factor of a few
//! to a hundred above anything IRL-1 can do) but physical, so a corrupted or hostile value is
//! refused at decode time while any real limit stays a job for the node that enforces it
//! (the base node clamps to 0.45 m/s; the wire only refuses 10 m/s and beyond).

use std::f64::consts::TAU;

use crate::validate::Range;

/// Most joints in one arm's [`JointState`](super::JointState).
pub const MAX_JOINTS: usize = 7;
/// Most wheels in a [`BaseState`](super::BaseState).
pub const MAX_WHEELS: usize = 8;

/// Joint angle, rad: one turn either way.
pub const JOINT_POSITION_RAD: Range = Range::symmetric(TAU);
/// Joint speed, rad/s.
pub const JOINT_VELOCITY_RADPS: Range = Range::symmetric(100.0);
/// Joint torque, N·m.
pub const JOINT_TORQUE_NM: Range = Range::symmetric(500.0);
/// Any force component, N.
pub const FORCE_N: Range = Range::symmetric(2000.0);
/// Torque of a wrench about an axis, N·m.
pub const WRENCH_TORQUE_NM: Range = Range::symmetric(2000.0);
/// A point on the robot in `{B}` (hand position), m.
pub const ROBOT_POINT_M: Range = Range::symmetric(10.0);
/// An angle that is physically one turn at most (shoulder tilt, steer angle), rad.
pub const ANGLE_RAD: Range = Range::symmetric(TAU);
/// Linear speed (base twist, command, wheel speed), m/s.
pub const LINEAR_SPEED_MPS: Range = Range::symmetric(10.0);
/// Yaw rate (base twist, command), rad/s.
pub const YAW_RATE_RADPS: Range = Range::symmetric(10.0);
/// Position in the odometry or world frame, m (100 km).
pub const WORLD_POSITION_M: Range = Range::symmetric(1.0e5);
/// Heading in the odometry or world frame, rad. Not necessarily wrapped to ±π.
pub const HEADING_RAD: Range = Range::symmetric(1.0e4);
/// A distance such as a clearance, m.
pub const DISTANCE_M: Range = Range::up_to(1.0e5);
/// Node uptime, s (about 300 years).
pub const UPTIME_S: Range = Range::up_to(1.0e10);
/// Any finite value (gauges, numeric parameters).
pub const FINITE: Range = Range {
    min: f64::MIN,
    max: f64::MAX,
};

/// Longest free-text reason (e-stop reason, parameter error), bytes of UTF-8.
pub const MAX_REASON_BYTES: usize = 256;
/// Longest text parameter value, bytes of UTF-8.
pub const MAX_TEXT_BYTES: usize = 1024;
/// Longest metric or parameter name, bytes.
pub const MAX_DOTTED_NAME_BYTES: usize = 64;
/// Most counters, and separately most gauges, in one diagnostics message.
pub const MAX_METRICS: usize = 256;
/// Most CAN frames in one tunnelled batch.
pub const MAX_CAN_FRAMES: usize = 512;
/// Most input events in one simulated gamepad message.
pub const MAX_INPUT_EVENTS: usize = 64;
/// Most wall segments in a simulator truth message.
pub const MAX_WALLS: usize = 256;

//! Planar pose and twist, shared by the base state and the simulator truth.

use serde::{Deserialize, Serialize};

use super::bounds;
use crate::validate::{ValidationError, check};

/// A planar pose: position and heading of `{B}` in the odometry (or world) frame.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Pose2 {
    /// x, m.
    pub x_m: f64,
    /// y, m.
    pub y_m: f64,
    /// Heading, rad, counter-clockwise from x. May be unwrapped (beyond ±π).
    pub yaw_rad: f64,
}

impl Pose2 {
    /// Checks the fields against [`bounds`].
    pub fn validate(&self) -> Result<(), ValidationError> {
        check("x_m", self.x_m, bounds::WORLD_POSITION_M)?;
        check("y_m", self.y_m, bounds::WORLD_POSITION_M)?;
        check("yaw_rad", self.yaw_rad, bounds::HEADING_RAD)
    }
}

/// A planar twist of `{B}`, expressed in `{B}` (x forward, y left).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Twist2 {
    /// Forward speed, m/s.
    pub x_mps: f64,
    /// Leftward speed, m/s.
    pub y_mps: f64,
    /// Yaw rate, rad/s, counter-clockwise positive.
    pub yaw_radps: f64,
}

impl Twist2 {
    /// Checks the fields against [`bounds`].
    pub fn validate(&self) -> Result<(), ValidationError> {
        check("x_mps", self.x_mps, bounds::LINEAR_SPEED_MPS)?;
        check("y_mps", self.y_mps, bounds::LINEAR_SPEED_MPS)?;
        check("yaw_radps", self.yaw_radps, bounds::YAW_RATE_RADPS)
    }
}

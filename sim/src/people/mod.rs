//! The people around the robot: a [`Guide`] who walks a path holding the grippers and pulls
//! with a bounded spring-damper, a [`GamepadOperator`] who drives the same path with the
//! paper's F710 mapping, and [`ScriptedForces`] for repeatable pushes.
//!
//! All three are deterministic: time comes in as arguments, randomness from a seed
//! (`rand_chacha`). Forces are returned in the world frame, per gripper (left, right).
//!
//! ```
//! use handguide_sim::people::{Guide, GuideParams, Hold};
//! use handguide_sim::world::World;
//!
//! let world = World::doorway();
//! let path = world.path("guide").expect("the doorway has a guide path").points().collect();
//! let guide = Guide::new(GuideParams::sample(7), path, Hold::Both, 7).expect("valid");
//! assert_eq!(guide.progress(), 0.0);
//! ```

mod gamepad;
mod guide;
mod path;
mod scripted;
#[cfg(test)]
mod tests;

pub use gamepad::{
    F710_DEAD_ZONE, GamepadOperator, GamepadParams, GamepadState, OperatorMode, SimulatedF710,
    f710_axis, f710_twist,
};
pub use guide::{Guide, GuideParams, HAIRPIN_WINDOW_M, Hold, bounded_pull};
pub use path::{Hairpin, PathTrack};
pub use scripted::{ForceFrame, ForceSegment, Grip, HandMove, ScriptedForces};

/// A person's parameters, path or script that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PeopleError {
    /// A field has a value that cannot be right.
    #[error("`{field}` {reason}")]
    Invalid {
        /// Name of the field (`walking_speed_mps`, `path[3]`, `[2].end_s`).
        field: String,
        /// What is wrong with it.
        reason: String,
    },
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> PeopleError {
    PeopleError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

/// `v` must be finite and within `[lo, hi]`.
fn finite_in(field: &str, v: f64, lo: f64, hi: f64) -> Result<(), PeopleError> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(invalid(field, format!("must be in [{lo}, {hi}], is {v}")))
    }
}

/// `angle` wrapped to `(−π, π]`.
fn wrap_angle(angle: f64) -> f64 {
    use std::f64::consts::PI;
    let w = (angle + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI { w + 2.0 * PI } else { w }
}

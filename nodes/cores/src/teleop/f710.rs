//! The paper's F710 mapping (section IV) and the gamepad state it reads: left stick x →
//! yaw rate, right stick y → `ẋ`, right stick x → `ẏ`, a 0.08 dead zone rescaled, the
//! robot's limits, zero unless the enable (deadman) button is held. The teleop node maps a
//! real gamepad with it; the simulator's gamepad operator produces the same state.

use handguide_control::guidance::Twist2;
use handguide_protocol::robot::VelocityLimits;
use serde::{Deserialize, Serialize};

/// Axes within this of centre read as 0; beyond it the axis is rescaled so that full
/// deflection is still 1.
pub const F710_DEAD_ZONE: f64 = 0.08;

/// A gamepad's state. Axes are in `[−1, 1]`, `x` positive to the right and `y` positive
/// up (pushed forward), as `gilrs` reports them.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct GamepadState {
    /// `[left x, left y, right x, right y]`, see the index constants.
    pub axes: [f64; 4],
    /// The enable (deadman) button is held.
    pub enable: bool,
}

impl GamepadState {
    /// Index of the left stick's x axis (yaw rate).
    pub const LEFT_X: usize = 0;
    /// Index of the left stick's y axis (unused).
    pub const LEFT_Y: usize = 1;
    /// Index of the right stick's x axis (lateral speed `ẏ`).
    pub const RIGHT_X: usize = 2;
    /// Index of the right stick's y axis (forward speed `ẋ`).
    pub const RIGHT_Y: usize = 3;

    /// Sticks centred, enable released.
    pub const RELEASED: GamepadState = GamepadState {
        axes: [0.0; 4],
        enable: false,
    };
}

/// One axis through the dead zone: clamped to `[−1, 1]`, 0 within [`F710_DEAD_ZONE`],
/// rescaled beyond it; a non-finite axis reads 0.
pub fn f710_axis(raw: f64) -> f64 {
    if !raw.is_finite() {
        return 0.0;
    }
    let a = raw.clamp(-1.0, 1.0);
    if a.abs() <= F710_DEAD_ZONE {
        0.0
    } else {
        a.signum() * (a.abs() - F710_DEAD_ZONE) / (1.0 - F710_DEAD_ZONE)
    }
}

/// The paper's F710 mapping (section IV): left stick x → yaw rate (left turns left, `θ̇ > 0`),
/// right stick y → `ẋ` (up is forward), right stick x → `ẏ` (right moves right, `ẏ < 0`),
/// each scaled to the limits; the planar speed is scaled down to `max_linear_mps` when
/// both right-stick axes are deflected. Zero unless the enable button is held.
pub fn f710_twist(state: &GamepadState, limits: &VelocityLimits) -> Twist2 {
    if !state.enable {
        return Twist2::ZERO;
    }
    let lin = finite_limit(limits.max_linear_mps);
    let ang = finite_limit(limits.max_angular_radps);
    let x = f710_axis(state.axes[GamepadState::RIGHT_Y]) * lin;
    let y = -f710_axis(state.axes[GamepadState::RIGHT_X]) * lin;
    let yaw = -f710_axis(state.axes[GamepadState::LEFT_X]) * ang;
    let speed = x.hypot(y);
    let scale = if speed > lin && speed > 0.0 {
        lin / speed
    } else {
        1.0
    };
    Twist2 {
        x_mps: x * scale,
        y_mps: y * scale,
        yaw_radps: yaw,
    }
}

fn finite_limit(v: f64) -> f64 {
    if v.is_finite() && v > 0.0 { v } else { 0.0 }
}

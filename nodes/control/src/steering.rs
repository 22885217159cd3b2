//! AZIMUT-3 four-wheel steering: body twist → ICR → per-wheel steer angle and drive speed,
//! with steering-range, steer-rate and drive-acceleration limits, a reorientation state
//! machine, and odometry from wheel feedback.
//!
//! # Geometry (all in `{B}`: x forward, y left, z up)
//!
//! Wheel `i` steers about a vertical axis meeting the floor at `r_s`. At steer angle `s` the
//! wheel rolls along `t(s) = (cos s, sin s)` and its contact point sits at
//! `r_c = r_s + d n(s)`, where `n(s) = ẑ × t(s) = (−sin s, cos s)` is the wheel's left normal
//! and `d` the signed lateral contact offset ([`WheelGeometry`]).
//!
//! # Inverse kinematics ([`wheel_targets`])
//!
//! For a body twist `(ẋ, ẏ, θ̇)` the rigid-body velocity of any point `p` is
//! `v(p) = (ẋ − θ̇ p_y, ẏ + θ̇ p_x)`. A wheel must not slide sideways, so the contact point's
//! velocity must be along `t(s)`:
//!
//! - `v(r_c) = v(r_s) + θ̇ ẑ × (d n) = v_s − θ̇ d t(s)`, with `v_s = v(r_s)` the steering-axis
//!   point velocity `(ẋ − θ̇ y_s, ẏ + θ̇ x_s)`. The offset term is along `t` (because
//!   `ẑ × n = −t ⊥ n`), so the lateral condition `v(r_c) · n = v_s · n = 0` does not involve
//!   `d`: **the heading is parallel to `v_s`**, `s ≡ atan2(v_s,y, v_s,x) (mod π)`.
//! - The **drive speed** at the contact point along `t(s)` is
//!   `u = v(r_c) · t(s) = v_s · t(s) − θ̇ d`.
//! - Flipping `s` by `π` with the speed reversed is the same rolling line, but `n` flips too,
//!   so the contact point moves to the other side of the axis (`r_s − d n`) and the speed is
//!   `u' = −v_s · t(s) − θ̇ d`, which is `−u` only when `θ̇ d = 0`.
//! - Where `v_s = 0` (the ICR on the steering axis) any heading works, with `u = −θ̇ d`: the
//!   heading is held.
//!
//! The ICR ([`icr_in_base_m`]) is where `v(p) = 0`: `p = (−ẏ / θ̇, ẋ / θ̇)`, none for a pure
//! translation. Yawing left (`θ̇ > 0`) while moving forward puts it on the `+y` side.
//!
//! Among the angles `s + kπ` inside `[steer_min, steer_max]` the one nearest the current
//! heading is chosen, with hysteresis ([`SteerBranchPolicy`]). The chassis allows ±105° on
//! IRL-1, a little over the π needed to reach every line, so when the ICR moves such that a
//! wheel's continuous solution leaves the range, the nearest admissible angle is ~180° away:
//! the wheels must stop and reorient ([`SteeringController`]).
//!
//! The kinematic solution assumes `ṡ = 0`. While a wheel steers, its contact point also moves
//! by `−d ṡ t(s)` (it swings around the axis); [`SteeringConfig::compensate_steer_rate`]
//! optionally adds `−d ṡ` to the drive speed so the tyre rolls instead of scrubbing, and the
//! odometry accounts for it from the measured steer rate.
//!
//! # Odometry ([`twist_from_wheels`], [`Pose2::integrate`])
//!
//! Each wheel gives its contact velocity `w_i = (u_i + d ṡ_i) t(s_i)`, which must equal
//! `v + θ̇ ẑ × r_c,i`. The least-squares twist over the wheels has a closed form about the
//! contact points' centroid `c̄` (with `δc_i = r_c,i − c̄`, `δw_i = w_i − w̄`):
//! `θ̇ = Σ δc_i × δw_i / Σ |δc_i|²` and `v = w̄ − θ̇ ẑ × c̄`. The residual per wheel reveals
//! inconsistent wheels (slip). A constant twist over `dt` is integrated as the exact arc.

mod controller;
mod geometry;
mod kinematics;
mod odometry;

pub use controller::{
    SteeringConfig, SteeringConfigError, SteeringController, SteeringOutput, SteeringState,
    WheelSetpoint,
};
pub use geometry::{GeometryError, SteeringGeometry, WHEEL_COUNT, WheelGeometry};
pub use kinematics::{
    ICR_MIN_YAW_RADPS, STEER_AXIS_MIN_SPEED_MPS, SteerBranchPolicy, WheelTarget,
    candidate_steer_angles, choose_steer, drive_speed_mps, icr_in_base_m, rigid_velocity_at,
    wheel_target, wheel_targets,
};
pub use odometry::{
    Odometry, OdometryUpdate, Pose2, TwistEstimate, WheelFeedback, twist_from_wheels,
};

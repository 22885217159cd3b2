//! The AZIMUT-3 base as a plant: four steering actuators, four drives, and the body motion
//! the wheels actually produce.
//!
//! This is the simulator's physics, written independently of the control crate's steering
//! and odometry (it must be able to catch their mistakes, so it shares none of their code).
//!
//! # Actuators
//!
//! Each **steering actuator** tracks its commanded angle (clamped to the chassis range
//! `[steer_min_rad, steer_max_rad]`) as a first-order response with time constant
//! [`STEER_TIME_CONSTANT_S`], rate-limited at `max_steer_rate_radps`:
//! `ṡ = clamp((s* − s) / τ, ±ṡ_max)`. The solution is advanced exactly (rate-limited ramp
//! until `|s* − s| = τ ṡ_max`, exponential after), so the result does not depend on `dt`.
//!
//! Each **drive** tracks its speed command (clamped to `±max_drive_speed_mps`) as fast as
//! `max_drive_accel_mps2` allows (exact ramp).
//!
//! # Body motion from the wheels
//!
//! Wheel `i` steers about a vertical axis meeting the floor at `r_s`; at steer angle `s` it
//! rolls along `t(s) = (cos s, sin s)` and its contact point is `r_c = r_s + d n(s)` with
//! `n(s) = (−sin s, cos s)` (all in `{B}`). The wheel hub sits above `r_c`; its velocity has
//! two parts: the body's rigid velocity at `r_c`, `v + ω ẑ × r_c`, and the swing of the hub
//! around the steering axis, `d/dt (d n(s)) = d ṡ n'(s) = −d ṡ t(s)`. Rolling without slip
//! means the hub moves at the drive speed `u` along `t(s)` and not at all sideways:
//!
//! ```text
//! v + ω ẑ × r_c,i − d_i ṡ_i t(s_i) = u_i t(s_i)
//! ⇔  v + ω ẑ × r_c,i = (u_i + d_i ṡ_i) t(s_i)        (two equations per wheel)
//! ```
//!
//! So a wheel steering in place with `u = −d ṡ` rolls around its axis and does not push the
//! body. Four wheels give eight equations for three unknowns `(v_x, v_y, ω)`; the plant takes
//! the least-squares solution. That is also the physical answer for equal viscous friction at
//! every contact: the slip forces `−c e_i` (with `e_i` the residual) then balance in force and
//! moment exactly when the normal equations hold. A wheel that has not reached its
//! commanded heading therefore scrubs instead of driving the body as if it had, and the
//! residual shows in [`BasePlant::slip_rms_mps`].
//!
//! # Pose
//!
//! [`BasePlant::step`] splits `dt` into sub-steps of at most [`MAX_SUBSTEP_S`]. In each, the
//! wheel state is taken at the sub-step's middle (heading), with the sub-step's exact mean
//! drive speed and steer rate; the resulting body twist is constant over the sub-step and the
//! pose of `{B}` in the world is advanced along the exact arc.

#[cfg(test)]
mod tests;

use handguide_control::guidance::Twist2;
use handguide_control::steering::Pose2;
use handguide_protocol::robot::BaseDescription;
use nalgebra::{Matrix3, Vector2, Vector3};

/// Number of wheel modules on AZIMUT-3.
pub const WHEEL_COUNT: usize = 4;

/// Time constant of the steering actuators' first-order response.
pub const STEER_TIME_CONSTANT_S: f64 = 0.05;

/// Longest internal integration step.
pub const MAX_SUBSTEP_S: f64 = 0.001;

/// A command to one wheel module, as its controller receives it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelCommand {
    /// Steer angle setpoint (0 = rolling along +x of `{B}`).
    pub steer_rad: f64,
    /// Drive speed setpoint at the contact point, along `t(s)`.
    pub drive_mps: f64,
}

/// What one wheel module is actually doing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelActual {
    /// Steer angle.
    pub steer_rad: f64,
    /// Steer rate (mean over the last sub-step).
    pub steer_rate_radps: f64,
    /// Drive speed at the contact point, along `t(s)`.
    pub drive_mps: f64,
    /// Contact point `r_s + d n(s)` in `{B}`.
    pub contact_in_base_m: Vector2<f64>,
}

/// A base description the plant cannot simulate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BasePlantError {
    /// A field has a value the plant cannot use.
    #[error("base plant: field `{field}` {reason}")]
    Invalid {
        /// Dotted path of the field in the base description (`wheels[2].max_steer_rate_radps`).
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The initial pose is not finite.
    #[error("base plant: initial pose must be finite, is {0:?}")]
    Pose(Pose2),
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> BasePlantError {
    BasePlantError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

/// Fixed parameters of one wheel module.
#[derive(Debug, Clone, Copy, PartialEq)]
struct WheelParams {
    axis_m: Vector2<f64>,
    offset_m: f64,
    steer_min_rad: f64,
    steer_max_rad: f64,
    max_steer_rate_radps: f64,
    max_drive_mps: f64,
    max_accel_mps2: f64,
}

impl WheelParams {
    fn from_description(
        desc: &handguide_protocol::robot::WheelDescription,
        at: &str,
    ) -> Result<Self, BasePlantError> {
        let finite = |name: &str, v: f64| {
            if v.is_finite() {
                Ok(v)
            } else {
                Err(invalid(
                    format!("{at}.{name}"),
                    format!("must be finite, is {v}"),
                ))
            }
        };
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(invalid(
                    format!("{at}.{name}"),
                    format!("must be > 0, is {v}"),
                ))
            }
        };
        let p = WheelParams {
            axis_m: Vector2::new(
                finite("steer_axis_xy_m[0]", desc.steer_axis_xy_m[0])?,
                finite("steer_axis_xy_m[1]", desc.steer_axis_xy_m[1])?,
            ),
            offset_m: finite("contact_offset_m", desc.contact_offset_m)?,
            steer_min_rad: finite("steer_min_rad", desc.steer_min_rad)?,
            steer_max_rad: finite("steer_max_rad", desc.steer_max_rad)?,
            max_steer_rate_radps: positive("max_steer_rate_radps", desc.max_steer_rate_radps)?,
            max_drive_mps: positive("max_drive_speed_mps", desc.max_drive_speed_mps)?,
            max_accel_mps2: positive("max_drive_accel_mps2", desc.max_drive_accel_mps2)?,
        };
        if p.steer_min_rad > p.steer_max_rad {
            return Err(invalid(
                format!("{at}.steer_max_rad"),
                format!(
                    "must not be below steer_min_rad ({} < {})",
                    p.steer_max_rad, p.steer_min_rad
                ),
            ));
        }
        Ok(p)
    }

    fn contact_m(&self, steer_rad: f64) -> Vector2<f64> {
        let (s, c) = steer_rad.sin_cos();
        self.axis_m + self.offset_m * Vector2::new(-s, c)
    }

    fn clamp_command(&self, cmd: WheelCommand) -> WheelCommand {
        WheelCommand {
            steer_rad: cmd.steer_rad.clamp(self.steer_min_rad, self.steer_max_rad),
            drive_mps: cmd.drive_mps.clamp(-self.max_drive_mps, self.max_drive_mps),
        }
    }
}

/// State of one wheel module.
#[derive(Debug, Clone, Copy, PartialEq)]
struct WheelState {
    steer_rad: f64,
    steer_rate_radps: f64,
    drive_mps: f64,
}

/// The steer angle after `h` seconds of `ṡ = clamp((target − s) / τ, ±rate)`, exactly.
fn advance_steer(steer: f64, target: f64, tau_s: f64, max_rate: f64, h: f64) -> f64 {
    if h <= 0.0 {
        return steer;
    }
    let mut err = target - steer;
    let mut h = h;
    let knee = tau_s * max_rate;
    if err.abs() > knee {
        // Rate-limited until the first-order rate drops to the limit.
        let ramp_s = (err.abs() - knee) / max_rate;
        if h <= ramp_s {
            return steer + err.signum() * max_rate * h;
        }
        h -= ramp_s;
        err = err.signum() * knee;
    }
    if tau_s <= 0.0 {
        return target;
    }
    target - err * (-h / tau_s).exp()
}

/// Drive speed after `h` seconds of accel-limited tracking, and its mean over those seconds.
fn advance_drive(speed: f64, target: f64, max_accel: f64, h: f64) -> (f64, f64) {
    if h <= 0.0 {
        return (speed, speed);
    }
    let gap = target - speed;
    let reach_s = gap.abs() / max_accel;
    if reach_s >= h {
        let end = speed + gap.signum() * max_accel * h;
        (end, 0.5 * (speed + end))
    } else {
        let mean = (0.5 * (speed + target) * reach_s + target * (h - reach_s)) / h;
        (target, mean)
    }
}

/// The least-squares body twist for per-wheel contact points and contact velocities, and the
/// sum over the wheels of the squared residual `|v + ω ẑ × r_c − w|²`.
fn least_squares_twist(
    contacts: &[Vector2<f64>; WHEEL_COUNT],
    velocities: &[Vector2<f64>; WHEEL_COUNT],
) -> (Twist2, f64) {
    // Rows per wheel: [1, 0, −r_y] and [0, 1, r_x] times (v_x, v_y, ω).
    let mut normal = Matrix3::<f64>::zeros();
    let mut rhs = Vector3::<f64>::zeros();
    for (r, w) in contacts.iter().zip(velocities) {
        let row_x = Vector3::new(1.0, 0.0, -r.y);
        let row_y = Vector3::new(0.0, 1.0, r.x);
        normal += row_x * row_x.transpose() + row_y * row_y.transpose();
        rhs += row_x * w.x + row_y * w.y;
    }
    // The normal matrix is positive definite whenever the contact points are not all the same
    // point, which `BasePlant::new` guarantees; the fallback only keeps this total.
    let Some(chol) = normal.cholesky() else {
        return (
            Twist2::ZERO,
            velocities.iter().map(|w| w.norm_squared()).sum(),
        );
    };
    let x = chol.solve(&rhs);
    let twist = Twist2 {
        x_mps: x[0],
        y_mps: x[1],
        yaw_radps: x[2],
    };
    let residual = contacts
        .iter()
        .zip(velocities)
        .map(|(r, w)| {
            let v = Vector2::new(x[0] - x[2] * r.y, x[1] + x[2] * r.x);
            (v - w).norm_squared()
        })
        .sum();
    (twist, residual)
}

/// `angle` wrapped to `(−π, π]`.
fn wrap_angle(angle: f64) -> f64 {
    use std::f64::consts::PI;
    let w = (angle + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI { w + 2.0 * PI } else { w }
}

/// `pose` moved along the exact arc of the body twist `twist` (constant in `{B}`) for `h`.
fn arc(pose: Pose2, twist: &Twist2, h: f64) -> Pose2 {
    let a = twist.yaw_radps * h;
    // Displacement in the starting body frame: ∫ R(ω τ) dτ · v.
    let (sin_term, cos_term) = if a.abs() < 1e-4 {
        // sin(a)/ω and (1 − cos a)/ω by their series (relative error below 1e-17).
        let a2 = a * a;
        (
            h * (1.0 - a2 / 6.0 + a2 * a2 / 120.0),
            h * a * (0.5 - a2 / 24.0 + a2 * a2 / 720.0),
        )
    } else {
        (a.sin() / twist.yaw_radps, (1.0 - a.cos()) / twist.yaw_radps)
    };
    let dx = sin_term * twist.x_mps - cos_term * twist.y_mps;
    let dy = cos_term * twist.x_mps + sin_term * twist.y_mps;
    let (s, c) = pose.yaw_rad.sin_cos();
    Pose2 {
        x_m: pose.x_m + c * dx - s * dy,
        y_m: pose.y_m + s * dx + c * dy,
        yaw_rad: wrap_angle(pose.yaw_rad + a),
    }
}

/// The simulated AZIMUT-3 base. See the module documentation for the model.
#[derive(Debug, Clone)]
pub struct BasePlant {
    params: [WheelParams; WHEEL_COUNT],
    state: [WheelState; WHEEL_COUNT],
    commands: [WheelCommand; WHEEL_COUNT],
    pose: Pose2,
    twist: Twist2,
    slip_rms_mps: f64,
    path_length_m: f64,
    rejected_commands: u64,
}

impl BasePlant {
    /// A base at rest at `pose` (`{B}` in the world), every wheel at steer 0 (clamped into its
    /// range) and drive 0, commanded to stay there.
    pub fn new(desc: &BaseDescription, pose: Pose2) -> Result<Self, BasePlantError> {
        if desc.wheels.len() != WHEEL_COUNT {
            return Err(invalid(
                "wheels",
                format!(
                    "must list {WHEEL_COUNT} wheel modules, lists {}",
                    desc.wheels.len()
                ),
            ));
        }
        if !(pose.x_m.is_finite() && pose.y_m.is_finite() && pose.yaw_rad.is_finite()) {
            return Err(BasePlantError::Pose(pose));
        }
        let mut params = Vec::with_capacity(WHEEL_COUNT);
        for (i, w) in desc.wheels.iter().enumerate() {
            params.push(WheelParams::from_description(w, &format!("wheels[{i}]"))?);
        }
        let params: [WheelParams; WHEEL_COUNT] = params
            .try_into()
            .map_err(|_| invalid("wheels", "internal: wheel count changed"))?;
        // The contact points must never all coincide, or the body twist is undetermined: the
        // steering axes must be spread further apart than the offsets can bring them together.
        let centroid = params.iter().map(|p| p.axis_m).sum::<Vector2<f64>>() / 4.0;
        let spread = params
            .iter()
            .map(|p| (p.axis_m - centroid).norm())
            .fold(0.0, f64::max);
        let max_offset = params.iter().map(|p| p.offset_m.abs()).fold(0.0, f64::max);
        if spread <= max_offset {
            return Err(invalid(
                "wheels",
                format!(
                    "steering axes are within {spread} m of their centroid, not more than the \
                     largest contact offset {max_offset} m: the contact points could coincide"
                ),
            ));
        }
        let state = params.map(|p| WheelState {
            steer_rad: 0.0f64.clamp(p.steer_min_rad, p.steer_max_rad),
            steer_rate_radps: 0.0,
            drive_mps: 0.0,
        });
        let commands = state.map(|s| WheelCommand {
            steer_rad: s.steer_rad,
            drive_mps: 0.0,
        });
        Ok(BasePlant {
            params,
            state,
            commands,
            pose: Pose2::new(pose.x_m, pose.y_m, wrap_angle(pose.yaw_rad)),
            twist: Twist2::ZERO,
            slip_rms_mps: 0.0,
            path_length_m: 0.0,
            rejected_commands: 0,
        })
    }

    /// Sets the wheel modules' setpoints (front-left, rear-left, rear-right, front-right: the
    /// description's order). Each is clamped to that actuator's own limits (steer range, drive
    /// speed). A wheel whose command has a non-finite value keeps its previous command, and
    /// the rejection is counted ([`BasePlant::rejected_commands`]).
    pub fn set_wheel_commands(&mut self, cmds: &[WheelCommand; WHEEL_COUNT]) {
        for ((held, cmd), p) in self.commands.iter_mut().zip(cmds).zip(&self.params) {
            if cmd.steer_rad.is_finite() && cmd.drive_mps.is_finite() {
                *held = p.clamp_command(*cmd);
            } else {
                self.rejected_commands += 1;
            }
        }
    }

    /// Advances the actuators and the body by `dt_s` (ignored unless finite and > 0).
    pub fn step(&mut self, dt_s: f64) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let substeps = (dt_s / MAX_SUBSTEP_S).ceil().max(1.0);
        let n = substeps as usize;
        let h = dt_s / substeps;
        let mut residual_sum = 0.0;
        for _ in 0..n {
            let mut contacts = [Vector2::zeros(); WHEEL_COUNT];
            let mut velocities = [Vector2::zeros(); WHEEL_COUNT];
            for i in 0..WHEEL_COUNT {
                let p = &self.params[i];
                let cmd = self.commands[i];
                let st = &mut self.state[i];
                let tau = STEER_TIME_CONSTANT_S;
                let mid = advance_steer(
                    st.steer_rad,
                    cmd.steer_rad,
                    tau,
                    p.max_steer_rate_radps,
                    h / 2.0,
                );
                let end =
                    advance_steer(st.steer_rad, cmd.steer_rad, tau, p.max_steer_rate_radps, h);
                let steer_rate = (end - st.steer_rad) / h;
                let (drive_end, drive_mean) =
                    advance_drive(st.drive_mps, cmd.drive_mps, p.max_accel_mps2, h);
                contacts[i] = p.contact_m(mid);
                let (s, c) = mid.sin_cos();
                velocities[i] = (drive_mean + p.offset_m * steer_rate) * Vector2::new(c, s);
                *st = WheelState {
                    steer_rad: end,
                    steer_rate_radps: steer_rate,
                    drive_mps: drive_end,
                };
            }
            let (twist, residual) = least_squares_twist(&contacts, &velocities);
            residual_sum += residual;
            self.pose = arc(self.pose, &twist, h);
            // The base origin moves at constant speed along the arc.
            self.path_length_m += twist.x_mps.hypot(twist.y_mps) * h;
            self.twist = twist;
        }
        self.slip_rms_mps = (residual_sum / (n * WHEEL_COUNT) as f64).sqrt();
    }

    /// The pose of `{B}` in the world.
    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    /// The body twist of the last sub-step, in `{B}`.
    pub fn body_twist(&self) -> Twist2 {
        self.twist
    }

    /// What each wheel module is doing, in the description's order.
    pub fn wheels(&self) -> [WheelActual; WHEEL_COUNT] {
        std::array::from_fn(|i| {
            let st = self.state[i];
            WheelActual {
                steer_rad: st.steer_rad,
                steer_rate_radps: st.steer_rate_radps,
                drive_mps: st.drive_mps,
                contact_in_base_m: self.params[i].contact_m(st.steer_rad),
            }
        })
    }

    /// The commands the actuators are tracking (after clamping and rejection).
    pub fn wheel_commands(&self) -> [WheelCommand; WHEEL_COUNT] {
        self.commands
    }

    /// How inconsistent the wheels were over the last step: the RMS over wheels and
    /// sub-steps of the rolling-constraint residual `|v + ω ẑ × r_c − (u + d ṡ) t|` (0 when
    /// every wheel agrees with one rigid motion).
    pub fn slip_rms_mps(&self) -> f64 {
        self.slip_rms_mps
    }

    /// Distance travelled by the origin of `{B}` since construction.
    pub fn path_length_m(&self) -> f64 {
        self.path_length_m
    }

    /// Number of per-wheel commands rejected for non-finite values.
    pub fn rejected_commands(&self) -> u64 {
        self.rejected_commands
    }

    /// A point fixed in `{B}` (e.g. a gripper from `base_from_hand`) in the world. The base
    /// moves in the plane, so `z` is unchanged.
    pub fn world_from_base_point(&self, p_base: Vector3<f64>) -> Vector3<f64> {
        let xy = self.world_from_base_vector(p_base);
        Vector3::new(xy.x + self.pose.x_m, xy.y + self.pose.y_m, xy.z)
    }

    /// A free vector (force, velocity) expressed in `{B}`, re-expressed in the world.
    pub fn world_from_base_vector(&self, v_base: Vector3<f64>) -> Vector3<f64> {
        let (s, c) = self.pose.yaw_rad.sin_cos();
        Vector3::new(
            c * v_base.x - s * v_base.y,
            s * v_base.x + c * v_base.y,
            v_base.z,
        )
    }

    /// A free vector (e.g. a force a person applies) expressed in the world, re-expressed in
    /// `{B}`.
    pub fn base_from_world_vector(&self, v_world: Vector3<f64>) -> Vector3<f64> {
        let (s, c) = self.pose.yaw_rad.sin_cos();
        Vector3::new(
            c * v_world.x + s * v_world.y,
            -s * v_world.x + c * v_world.y,
            v_world.z,
        )
    }

    /// World velocity of a point at `p_base` in `{B}` that moves at `v_rel_base` relative to
    /// `{B}` (e.g. a gripper on a moving arm): `R (v_rel + ω ẑ × p + v)`, with the body twist
    /// of the last sub-step.
    pub fn world_velocity_of_base_point(
        &self,
        p_base: Vector3<f64>,
        v_rel_base: Vector3<f64>,
    ) -> Vector3<f64> {
        let t = self.twist;
        let v_base = Vector3::new(
            t.x_mps - t.yaw_radps * p_base.y + v_rel_base.x,
            t.y_mps + t.yaw_radps * p_base.x + v_rel_base.y,
            v_rel_base.z,
        );
        self.world_from_base_vector(v_base)
    }
}

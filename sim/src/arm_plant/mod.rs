//! The arm plant: rigid-body dynamics of one compliant IRL-1 arm driven by its differential
//! elastic actuators (DEAs), pulled by the people around it.
//!
//! # Model
//!
//! ```text
//! M(q) q̈ + C(q, q̇) q̇ + g(q) = τ_act − τ_friction + τ_limits + Σ_i J_iᵀ f_i
//! ```
//!
//! * `M` (composite-rigid-body algorithm), `C q̇` and `g` (recursive Newton-Euler) are the
//!   plant's own, over the link inertials and the gripper point mass at `{H}` (module
//!   `rnea`), using only the frames of [`ArmModel::forward`]: an independent path from the
//!   control crate's Jacobian-transpose gravity compensation, so the two check each other.
//! * **The arm base `{B}` is treated as inertial.** The base of a walking-speed robot
//!   accelerates at well under 1 m/s² and turns at ≤ 0.5 rad/s; the inertial forces that
//!   induces on a 3 kg arm (≲ 3 N, mostly constant during a walk) are neglected against the
//!   guiding forces. A runner that wants them can add them as [`ExternalForce`]s.
//! * Actuators: the torque each DEA delivers (and its torque sensor reads,
//!   [`ArmPlant::actuator_torque_nm`]) follows the command through a first-order lag of time
//!   constant [`ArmPlantParams::torque_time_constant_s`], `τ(t) = τ_cmd + (τ_0 − τ_cmd)
//!   e^{−t/T}`, evaluated exactly at the integrator's stage times for a command held over the
//!   step. The command is first clamped to the joint's `max_torque_nm`, so the delivered
//!   torque never exceeds it.
//! * Friction per joint: viscous `b_v q̇` plus Coulomb `τ_c tanh(q̇ / v_s)`, smoothed over
//!   [`COULOMB_SMOOTHING_RADPS`] (zero at rest, so static equilibria are exact).
//! * Joint limits: a one-sided spring-damper `k_l · penetration + b_l · q̇` beyond each limit,
//!   the damper limited so that the stop only ever pushes the joint out (never pulls it in).
//! * External forces ([`ExternalForce`]): point forces in `{B}` on the hand or on any link,
//!   mapped to joint torques by virtual work, `τ = J_vᵀ f`, re-evaluated at every stage
//!   (the force is fixed in `{B}`; its point of application moves with the arm).
//!
//! # Integrator
//!
//! Each step is split (Lie splitting) into
//!
//! 1. the dissipation (friction and stop damping), linearly implicit:
//!    `(M + Δt D) Δq̇ = Δt τ_diss(q̇)`, with `D = −∂τ_diss/∂q̇ ≥ 0` diagonal. Unconditionally
//!    stable and never adds energy; this matters, because the smoothed Coulomb friction acts
//!    like a 3 N·m·s/rad damper near rest while the roll joint of a straight arm has about
//!    1e-3 kg·m² of inertia (an explicit step at 1 ms would blow up);
//! 2. classic RK4 on the conservative dynamics and the inputs,
//!    `q̈ = M⁻¹ (τ_act(t) + τ_stop springs + Σ Jᵀf − C q̇ − g)`.
//!
//! Why RK4 and not symplectic Euler: with a configuration-dependent `M(q)` the Hamiltonian
//! is not separable, and semi-implicit Euler then drifts. The free, lossless IRL-1 arm is a
//! chaotic 4-link pendulum that whips its low-inertia roll joint to ~100 rad/s: symplectic
//! Euler at 1 ms gained or lost up to 4 J of a 5 J swing over 5 s, RK4 keeps it within
//! 3e-5 J (tests `lossless_*`). RK4 costs four mass-matrix solves per step (≈ 4 µs per
//! arm-millisecond in release). The stop springs are the one non-smooth force: a step
//! that may cross into or out of a stop is cut into pieces of at most
//! [`STOP_CROSSING_RESOLUTION_RAD`] of travel, and steps inside a stop into pieces of at most
//! [`CONTACT_SUBSTEP_S`] (`ω h ≤ 0.15` for the stiffest stop mode); with that, the lossless
//! arm banging into its stops keeps its energy within 1.1e-4 J over 5 s and never gains
//! more than 2e-5 J. A step longer than [`MAX_SUBSTEP_S`] is split into equal substeps, so
//! the plant stays accurate whatever period the runner uses.
//!
//! # Faults
//!
//! A non-finite or negative step, or a non-finite torque command, is refused without
//! touching the state. Should the state itself ever become non-finite (absurd forces), the
//! plant keeps its last finite pose, zeroes its velocity, records the [`ArmPlantError`] in
//! [`ArmPlant::fault`] and stops moving until [`ArmPlant::set_state`] is called. It never
//! returns NaN.
//!
//! # Example
//!
//! ```
//! use handguide_control::kinematics::ArmModel;
//! use handguide_protocol::robot::RobotDescription;
//! use handguide_sim::arm_plant::{ArmPlant, ArmPlantParams};
//!
//! let robot = RobotDescription::irl1();
//! let model = ArmModel::new(&robot.arms.left, robot.gravity_mps2).unwrap();
//! let mut arm = ArmPlant::new(model, ArmPlantParams::default(), &[0.0, -0.45, 0.0, 0.9]).unwrap();
//! // No torque: the arm falls; the tilt joint (index 1) swings down.
//! for _ in 0..100 {
//!     arm.step(0.001);
//! }
//! assert!(arm.q_rad()[1] < -0.5 && arm.qd_radps()[1] < 0.0);
//! ```

// Dense joint-space linear algebra over fixed arrays reads best with index loops.
#![allow(clippy::needless_range_loop)]

mod rnea;
#[cfg(test)]
mod tests;

use handguide_control::kinematics::{ArmModel, ArmPoses, MAX_DOF};
use nalgebra::Vector3;
use rnea::{JointMat, LinkFrames, V3, cholesky_solve, cross, dot, sub};

/// Velocity over which the Coulomb friction is smoothed: `τ_c tanh(q̇ / v_s)`.
pub const COULOMB_SMOOTHING_RADPS: f64 = 0.01;

/// While a joint may enter or leave a stop, the substep is cut so that it moves at most this
/// far per piece.
pub const STOP_CROSSING_RESOLUTION_RAD: f64 = 0.002;

/// Longest substep while a joint is in a stop: the stop spring is the stiffest thing in the
/// plant (≈ 600 rad/s on IRL-1's straight-arm roll joint), and RK4 damps an oscillation by
/// `(ω h)⁶ / 144` per step.
pub const CONTACT_SUBSTEP_S: f64 = 0.00025;

/// Longest integration substep; [`ArmPlant::step`] splits longer steps.
pub const MAX_SUBSTEP_S: f64 = 0.001;

/// Physical parameters of the plant that the robot description does not hold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmPlantParams {
    /// Time constant of the first-order DEA torque response (s); 0 makes it instantaneous.
    pub torque_time_constant_s: f64,
    /// Viscous joint friction `b_v` (N·m·s/rad).
    pub viscous_friction_nms_per_rad: f64,
    /// Coulomb joint friction `τ_c` (N·m), smoothed over [`COULOMB_SMOOTHING_RADPS`].
    pub coulomb_friction_nm: f64,
    /// Stiffness of the joint-limit stops (N·m/rad of penetration).
    pub limit_stiffness_nm_per_rad: f64,
    /// Damping of the joint-limit stops while penetrated (N·m·s/rad).
    pub limit_damping_nms_per_rad: f64,
}

impl Default for ArmPlantParams {
    /// 3 ms DEA torque bandwidth, 0.02 N·m·s/rad viscous and 0.03 N·m Coulomb friction,
    /// 300 N·m/rad and 3 N·m·s/rad limit stops.
    fn default() -> Self {
        Self {
            torque_time_constant_s: 0.003,
            viscous_friction_nms_per_rad: 0.02,
            coulomb_friction_nm: 0.03,
            limit_stiffness_nm_per_rad: 300.0,
            limit_damping_nms_per_rad: 3.0,
        }
    }
}

impl ArmPlantParams {
    /// No friction, no limit damping (the stops stay as conservative springs): for energy
    /// tests.
    pub fn lossless() -> Self {
        Self {
            viscous_friction_nms_per_rad: 0.0,
            coulomb_friction_nm: 0.0,
            limit_damping_nms_per_rad: 0.0,
            ..Self::default()
        }
    }

    fn validate(&self) -> Result<(), ArmPlantError> {
        for (field, value) in [
            ("torque_time_constant_s", self.torque_time_constant_s),
            (
                "viscous_friction_nms_per_rad",
                self.viscous_friction_nms_per_rad,
            ),
            ("coulomb_friction_nm", self.coulomb_friction_nm),
            (
                "limit_stiffness_nm_per_rad",
                self.limit_stiffness_nm_per_rad,
            ),
            ("limit_damping_nms_per_rad", self.limit_damping_nms_per_rad),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ArmPlantError::InvalidParam { field, value });
            }
        }
        Ok(())
    }
}

/// A force applied to the arm by a person or an obstacle, expressed in `{B}`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ExternalForce {
    /// A pure force at the hand point `{H}`.
    AtHand {
        /// The force, in `{B}` (N).
        force_base_n: Vector3<f64>,
    },
    /// A pure force at a point fixed on a link.
    OnLink {
        /// The link (the one joint `link` moves, 0 = first from the shoulder).
        link: usize,
        /// The point, in joint frame `link` (m).
        point_in_link_m: Vector3<f64>,
        /// The force, in `{B}` (N).
        force_base_n: Vector3<f64>,
    },
}

/// Energy of the arm (J).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmEnergy {
    /// `½ q̇ᵀ M(q) q̇`.
    pub kinetic_j: f64,
    /// Gravity potential `Σ m_i g z(c_i) + m_H g z(H)`, zero at the floor of `{B}`.
    pub potential_j: f64,
}

impl ArmEnergy {
    /// Kinetic plus gravity potential.
    pub fn total_j(&self) -> f64 {
        self.kinetic_j + self.potential_j
    }
}

/// Why the plant refused an input or stopped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ArmPlantError {
    /// A slice does not have one entry per joint.
    #[error("{what}: expected {expected} values, got {got}")]
    WrongLength {
        /// `initial positions`, `positions`, `velocities` or `torque command`.
        what: &'static str,
        /// Number of joints.
        expected: usize,
        /// The length passed.
        got: usize,
    },
    /// An input value is NaN or infinite.
    #[error("{what}[{joint}] is not finite ({value})")]
    NonFinite {
        /// Which input.
        what: &'static str,
        /// Joint index.
        joint: usize,
        /// The refused value.
        value: f64,
    },
    /// A plant parameter is negative or not finite.
    #[error("plant parameter {field} = {value} must be finite and >= 0")]
    InvalidParam {
        /// The field of [`ArmPlantParams`].
        field: &'static str,
        /// The refused value.
        value: f64,
    },
    /// The integration produced a non-finite state or a singular mass matrix; the plant
    /// stopped at its last finite pose.
    #[error("the arm simulation diverged after {steps} steps; it stopped at its last finite pose")]
    Diverged {
        /// Substeps taken before the failure.
        steps: u64,
    },
}

/// The simulated arm. Build once, then [`set_torque_command_nm`](Self::set_torque_command_nm),
/// [`set_external_forces`](Self::set_external_forces) and [`step`](Self::step) every cycle;
/// stepping never allocates.
#[derive(Debug, Clone)]
pub struct ArmPlant {
    model: ArmModel,
    params: ArmPlantParams,
    dof: usize,
    q: [f64; MAX_DOF],
    qd: [f64; MAX_DOF],
    tau_act: [f64; MAX_DOF],
    tau_cmd: [f64; MAX_DOF],
    max_torque: [f64; MAX_DOF],
    limits: [(f64, f64); MAX_DOF],
    poses: ArmPoses,
    external: Vec<ExternalForce>,
    rejected_forces: u64,
    rejected_steps: u64,
    steps: u64,
    fault: Option<ArmPlantError>,
}

fn check_values(
    what: &'static str,
    values: &[f64],
    dof: usize,
) -> Result<[f64; MAX_DOF], ArmPlantError> {
    if values.len() != dof {
        return Err(ArmPlantError::WrongLength {
            what,
            expected: dof,
            got: values.len(),
        });
    }
    let mut out = [0.0; MAX_DOF];
    for (joint, (o, &value)) in out.iter_mut().zip(values).enumerate() {
        if !value.is_finite() {
            return Err(ArmPlantError::NonFinite { what, joint, value });
        }
        *o = value;
    }
    Ok(out)
}

impl ArmPlant {
    /// A plant at rest at `q0_rad` (one finite angle per joint; positions beyond a limit are
    /// allowed and pushed back by the stop), with zero torque command and no external force.
    pub fn new(
        model: ArmModel,
        params: ArmPlantParams,
        q0_rad: &[f64],
    ) -> Result<Self, ArmPlantError> {
        params.validate()?;
        let dof = model.dof();
        let q = check_values("initial positions", q0_rad, dof)?;
        let poses = Self::poses_of(&model, &q)?;
        let mut max_torque = [0.0; MAX_DOF];
        let mut limits = [(0.0, 0.0); MAX_DOF];
        for (i, j) in model.joints().iter().enumerate() {
            max_torque[i] = j.limits.max_torque_nm.abs();
            limits[i] = (j.limits.min_rad, j.limits.max_rad);
        }
        Ok(Self {
            model,
            params,
            dof,
            q,
            qd: [0.0; MAX_DOF],
            tau_act: [0.0; MAX_DOF],
            tau_cmd: [0.0; MAX_DOF],
            max_torque,
            limits,
            poses,
            external: Vec::with_capacity(4),
            rejected_forces: 0,
            rejected_steps: 0,
            steps: 0,
            fault: None,
        })
    }

    fn poses_of(model: &ArmModel, q: &[f64; MAX_DOF]) -> Result<ArmPoses, ArmPlantError> {
        model
            .forward(&q[..model.dof()])
            .map_err(|_| ArmPlantError::Diverged { steps: 0 })
    }

    /// The arm model (kinematics and inertials).
    pub fn model(&self) -> &ArmModel {
        &self.model
    }

    /// The plant parameters.
    pub fn params(&self) -> &ArmPlantParams {
        &self.params
    }

    /// Joint positions (rad), what the joint encoders read.
    pub fn q_rad(&self) -> &[f64] {
        &self.q[..self.dof]
    }

    /// Joint velocities (rad/s).
    pub fn qd_radps(&self) -> &[f64] {
        &self.qd[..self.dof]
    }

    /// Torque each actuator delivers now (N·m): what the DEA torque sensors read.
    pub fn actuator_torque_nm(&self) -> &[f64] {
        &self.tau_act[..self.dof]
    }

    /// The torque command in force, already clamped to each joint's `max_torque_nm`.
    pub fn torque_command_nm(&self) -> &[f64] {
        &self.tau_cmd[..self.dof]
    }

    /// Sets the actuator torque command (one finite value per joint; clamped to
    /// `max_torque_nm`). On error the previous command stays in force.
    pub fn set_torque_command_nm(&mut self, tau: &[f64]) -> Result<(), ArmPlantError> {
        let tau = check_values("torque command", tau, self.dof)?;
        for i in 0..self.dof {
            self.tau_cmd[i] = tau[i].clamp(-self.max_torque[i], self.max_torque[i]);
        }
        Ok(())
    }

    /// Sets the torque command and makes every actuator already deliver it, as if it had been
    /// commanded for a long time: for scenarios that start (or put the arm somewhere) with the
    /// controller already holding it. Validated like
    /// [`set_torque_command_nm`](Self::set_torque_command_nm).
    pub fn preload_torque_nm(&mut self, tau: &[f64]) -> Result<(), ArmPlantError> {
        self.set_torque_command_nm(tau)?;
        self.tau_act = self.tau_cmd;
        Ok(())
    }

    /// Replaces the set of external forces (empty: none). A force with a non-finite
    /// component or on a link that does not exist is dropped and counted in
    /// [`rejected_external_forces`](Self::rejected_external_forces). Allocates only when
    /// the set grows past every earlier one.
    pub fn set_external_forces(&mut self, forces: &[ExternalForce]) {
        self.external.clear();
        for f in forces {
            let ok = match f {
                ExternalForce::AtHand { force_base_n } => {
                    force_base_n.iter().all(|v| v.is_finite())
                }
                ExternalForce::OnLink {
                    link,
                    point_in_link_m,
                    force_base_n,
                } => {
                    *link < self.dof
                        && force_base_n.iter().all(|v| v.is_finite())
                        && point_in_link_m.iter().all(|v| v.is_finite())
                }
            };
            if ok {
                self.external.push(*f);
            } else {
                self.rejected_forces += 1;
            }
        }
    }

    /// The external forces in force.
    pub fn external_forces(&self) -> &[ExternalForce] {
        &self.external
    }

    /// How many external forces [`set_external_forces`](Self::set_external_forces) dropped.
    pub fn rejected_external_forces(&self) -> u64 {
        self.rejected_forces
    }

    /// How many calls to [`step`](Self::step) were refused (negative or non-finite `dt`).
    pub fn rejected_steps(&self) -> u64 {
        self.rejected_steps
    }

    /// Why the plant stopped, if it did.
    pub fn fault(&self) -> Option<&ArmPlantError> {
        self.fault.as_ref()
    }

    /// Puts the arm at `q_rad` moving at `qd_radps` (a scenario set-up or a test "putting
    /// the arm somewhere"); clears a fault. The actuator torques are left as they are: they
    /// are the motors' state, not the arm's.
    pub fn set_state(&mut self, q_rad: &[f64], qd_radps: &[f64]) -> Result<(), ArmPlantError> {
        let q = check_values("positions", q_rad, self.dof)?;
        let qd = check_values("velocities", qd_radps, self.dof)?;
        self.poses = Self::poses_of(&self.model, &q)?;
        self.q = q;
        self.qd = qd;
        self.fault = None;
        Ok(())
    }

    /// Advances the simulation by `dt_s` seconds (normally 1 ms at the runner's 1 kHz).
    /// Steps longer than [`MAX_SUBSTEP_S`] are split into equal substeps; `dt_s = 0` does
    /// nothing; a negative or non-finite `dt_s` is refused (counted in
    /// [`rejected_steps`](Self::rejected_steps)). Does nothing while [`fault`](Self::fault)
    /// is set.
    pub fn step(&mut self, dt_s: f64) {
        if !(dt_s.is_finite() && dt_s >= 0.0) {
            self.rejected_steps += 1;
            return;
        }
        if dt_s == 0.0 || self.fault.is_some() {
            return;
        }
        // The tolerance keeps an exact multiple (1 ms, or 1e-3 computed as 1/1000) one step.
        let substeps = (dt_s / MAX_SUBSTEP_S * (1.0 - 1e-12)).ceil().max(1.0);
        if substeps > 1e6 {
            // More than 1000 s in one call: not a runner, a bug; refuse it.
            self.rejected_steps += 1;
            return;
        }
        let h = dt_s / substeps;
        for _ in 0..substeps as u64 {
            let refined = self.stop_crossing_refinement(h);
            for _ in 0..refined {
                if let Err(e) = self.substep(h / refined as f64) {
                    self.qd = [0.0; MAX_DOF];
                    self.fault = Some(e);
                    return;
                }
            }
        }
    }

    /// How many pieces a substep of `h` is cut into: 1, unless a joint may enter or leave a
    /// stop during it (then enough that it moves at most [`STOP_CROSSING_RESOLUTION_RAD`] per
    /// piece, up to 64) or is in a stop (pieces of at most [`CONTACT_SUBSTEP_S`]). The stop force has a kink where contact begins, which costs RK4 its
    /// accuracy on the one step that straddles it.
    fn stop_crossing_refinement(&self, h: f64) -> u32 {
        let mut pieces: f64 = 1.0;
        for i in 0..self.dof {
            let travel = 1.5 * h * self.qd[i];
            let (a, b) = (self.q[i], self.q[i] + travel);
            let (lo, hi) = (a.min(b), a.max(b));
            let (min, max) = self.limits[i];
            if (lo <= min && min <= hi) || (lo <= max && max <= hi) {
                pieces = pieces.max((travel.abs() / STOP_CROSSING_RESOLUTION_RAD).ceil());
            }
            if self.q[i] < min || self.q[i] > max {
                pieces = pieces.max((h / CONTACT_SUBSTEP_S * (1.0 - 1e-12)).ceil());
            }
        }
        pieces.clamp(1.0, 64.0) as u32
    }

    fn substep(&mut self, h: f64) -> Result<(), ArmPlantError> {
        let n = self.dof;
        let diverged = ArmPlantError::Diverged { steps: self.steps };
        // Actuator lag, exact for a command held over the step: τ(t) = τ_cmd + gap e^{−t/T}.
        let tc = self.params.torque_time_constant_s;
        let (half, end) = if tc > 0.0 {
            ((-0.5 * h / tc).exp(), (-h / tc).exp())
        } else {
            (0.0, 0.0)
        };
        let mut tau = [[0.0; MAX_DOF]; 3];
        for i in 0..n {
            let gap = self.tau_act[i] - self.tau_cmd[i];
            tau[0][i] = self.tau_act[i];
            tau[1][i] = self.tau_cmd[i] + gap * half;
            tau[2][i] = self.tau_cmd[i] + gap * end;
        }
        let q0 = self.q;

        // 1. Dissipation (friction, stop damping), linearly implicit, at the current pose.
        let frames = LinkFrames::new(&self.model, &self.poses);
        let mass = frames.mass_matrix();
        let (force, damping) = self.dissipation(&q0, &self.qd);
        let mut a = mass;
        let mut rhs = [0.0; MAX_DOF];
        for i in 0..n {
            a[i][i] += h * damping[i];
            rhs[i] = h * force[i];
        }
        let dqd = cholesky_solve(&a, &rhs, n).ok_or(diverged.clone())?;
        let mut v1 = self.qd;
        for i in 0..n {
            v1[i] += dqd[i];
        }

        // 2. RK4 on the conservative dynamics and the inputs.
        let acc1 = self
            .acceleration(&self.poses, &frames, &mass, &q0, &v1, &tau[0])
            .ok_or(diverged.clone())?;
        let stage = |x: &[f64; MAX_DOF], dx: &[f64; MAX_DOF], s: f64| {
            let mut out = *x;
            for i in 0..n {
                out[i] += s * dx[i];
            }
            out
        };
        let q2 = stage(&q0, &v1, 0.5 * h);
        let v2 = stage(&v1, &acc1, 0.5 * h);
        let acc2 = self
            .acceleration_at(&q2, &v2, &tau[1])
            .ok_or(diverged.clone())?;
        let q3 = stage(&q0, &v2, 0.5 * h);
        let v3 = stage(&v1, &acc2, 0.5 * h);
        let acc3 = self
            .acceleration_at(&q3, &v3, &tau[1])
            .ok_or(diverged.clone())?;
        let q4 = stage(&q0, &v3, h);
        let v4 = stage(&v1, &acc3, h);
        let acc4 = self
            .acceleration_at(&q4, &v4, &tau[2])
            .ok_or(diverged.clone())?;
        let mut q = q0;
        let mut qd = v1;
        for i in 0..n {
            q[i] += h / 6.0 * (v1[i] + 2.0 * v2[i] + 2.0 * v3[i] + v4[i]);
            qd[i] += h / 6.0 * (acc1[i] + 2.0 * acc2[i] + 2.0 * acc3[i] + acc4[i]);
        }
        if q[..n]
            .iter()
            .chain(&qd[..n])
            .chain(&tau[2][..n])
            .any(|v| !v.is_finite())
        {
            return Err(diverged);
        }
        self.poses = Self::poses_of(&self.model, &q).map_err(|_| diverged)?;
        self.q = q;
        self.qd = qd;
        self.tau_act = tau[2];
        self.steps += 1;
        Ok(())
    }

    /// `q̈` of the conservative dynamics with actuator torque `tau`, at `q`, `qd`.
    fn acceleration_at(
        &self,
        q: &[f64; MAX_DOF],
        qd: &[f64; MAX_DOF],
        tau: &[f64; MAX_DOF],
    ) -> Option<[f64; MAX_DOF]> {
        let poses = Self::poses_of(&self.model, q).ok()?;
        let frames = LinkFrames::new(&self.model, &poses);
        let mass = frames.mass_matrix();
        self.acceleration(&poses, &frames, &mass, q, qd, tau)
    }

    /// `q̈ = M⁻¹ (τ_act + τ_stop springs + Σ Jᵀf − C q̇ − g)`.
    fn acceleration(
        &self,
        poses: &ArmPoses,
        frames: &LinkFrames,
        mass: &JointMat,
        q: &[f64; MAX_DOF],
        qd: &[f64; MAX_DOF],
        tau: &[f64; MAX_DOF],
    ) -> Option<[f64; MAX_DOF]> {
        let bias = frames.bias(qd, self.model.gravity_mps2());
        let k = self.params.limit_stiffness_nm_per_rad;
        let mut rhs = [0.0; MAX_DOF];
        for i in 0..self.dof {
            let (min, max) = self.limits[i];
            let stop = if q[i] > max {
                -k * (q[i] - max)
            } else if q[i] < min {
                k * (min - q[i])
            } else {
                0.0
            };
            rhs[i] = tau[i] + stop - bias[i];
        }
        for f in &self.external {
            let (link, point, force) = match f {
                ExternalForce::AtHand { force_base_n } => (self.dof - 1, frames.hand, force_base_n),
                ExternalForce::OnLink {
                    link,
                    point_in_link_m,
                    force_base_n,
                } => (
                    *link,
                    poses.point_in_base_m(*link, point_in_link_m).into(),
                    force_base_n,
                ),
            };
            let force: V3 = (*force).into();
            for (j, t) in rhs.iter_mut().enumerate().take(link + 1) {
                let column = cross(frames.axis[j], sub(point, frames.origin[j]));
                *t += dot(column, force);
            }
        }
        cholesky_solve(mass, &rhs, self.dof)
    }

    /// Friction and stop-damping torques at `q`, `qd`, and their (non-negative, diagonal)
    /// derivative with respect to `−q̇`.
    fn dissipation(
        &self,
        q: &[f64; MAX_DOF],
        qd: &[f64; MAX_DOF],
    ) -> ([f64; MAX_DOF], [f64; MAX_DOF]) {
        let p = &self.params;
        let mut force = [0.0; MAX_DOF];
        let mut damping = [0.0; MAX_DOF];
        for i in 0..self.dof {
            let v = qd[i];
            let s = (v / COULOMB_SMOOTHING_RADPS).tanh();
            force[i] = -p.viscous_friction_nms_per_rad * v - p.coulomb_friction_nm * s;
            damping[i] = p.viscous_friction_nms_per_rad
                + p.coulomb_friction_nm / COULOMB_SMOOTHING_RADPS * (1.0 - s * s);
            // Stop damping, limited so that spring + damper never pull into the stop.
            let (min, max) = self.limits[i];
            let pen = if q[i] > max {
                q[i] - max
            } else if q[i] < min {
                q[i] - min
            } else {
                continue;
            };
            let spring = -p.limit_stiffness_nm_per_rad * pen;
            let damper = -p.limit_damping_nms_per_rad * v;
            if (spring + damper) * spring >= 0.0 {
                force[i] += damper;
                damping[i] += p.limit_damping_nms_per_rad;
            } else {
                force[i] -= spring;
            }
        }
        (force, damping)
    }

    /// Every frame of the arm now, in `{B}`.
    pub fn poses(&self) -> ArmPoses {
        self.poses
    }

    /// The hand point `{H}` in `{B}` (m).
    pub fn hand_in_base_m(&self) -> Vector3<f64> {
        self.poses.hand_position_m()
    }

    /// Velocity of the hand point in `{B}` (m/s), `J_v(H) q̇`.
    pub fn hand_velocity_base_mps(&self) -> Vector3<f64> {
        let hand = self.poses.hand_position_m();
        (0..self.dof)
            .map(|j| ArmModel::linear_column(&self.poses, j, &hand) * self.qd[j])
            .sum()
    }

    /// Kinetic energy `½ q̇ᵀ M q̇` and gravity potential energy.
    pub fn energy(&self) -> ArmEnergy {
        let frames = LinkFrames::new(&self.model, &self.poses);
        let mass = frames.mass_matrix();
        let mut kinetic = 0.0;
        for i in 0..self.dof {
            for j in 0..self.dof {
                kinetic += 0.5 * self.qd[i] * mass[i][j] * self.qd[j];
            }
        }
        ArmEnergy {
            kinetic_j: kinetic,
            potential_j: frames.potential_energy(self.model.gravity_mps2()),
        }
    }

    /// Energy stored in the joint-limit stops, `Σ ½ k_l · penetration²` (J).
    pub fn limit_spring_energy_j(&self) -> f64 {
        let k = self.params.limit_stiffness_nm_per_rad;
        (0..self.dof)
            .map(|i| {
                let (min, max) = self.limits[i];
                let pen = (self.q[i] - max).max(min - self.q[i]).max(0.0);
                0.5 * k * pen * pen
            })
            .sum()
    }
}

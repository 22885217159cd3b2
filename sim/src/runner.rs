//! The headless runner: a scenario played at a fixed physics rate with a simple built-in
//! controller — the control core called directly, no Zenoh, no CAN.
//!
//! # One physics step (1 ms by default)
//!
//! 1. **Operator.** The gripper positions in the world are the base pose composed with each
//!    arm's hand point in `{B}`; their world velocities add the base's rigid motion to the
//!    arm's own. The guide (or the script) returns world-frame forces; they are rotated into
//!    `{B}` and applied at the hands. The gamepad operator instead produces a stick state at
//!    the guidance rate.
//! 2. **Arm control** (every `physics_hz / arm_control_hz` steps): each arm's
//!    [`ImpedanceController`] (gravity compensation, Table II gains, references at the home
//!    pose `[0, −0.45, 0, 0.9]`) reads the joints and commands the [`ArmPlant`].
//! 3. **Guidance** (every `physics_hz / guidance_hz` steps): the [`Estimator`] of each arm,
//!    then [`Guidance`], give a limited base twist; for the gamepad the F710 mapping, then the
//!    same [`TwistLimits`]. The twist is "sent" to the base controller (unless a
//!    `command_loss` fault swallows it).
//! 4. **Base control** (every `physics_hz / base_control_hz` steps): the last command
//!    received (zero once older than `steering.command_timeout_s`) goes through the
//!    [`SteeringController`]; its wheel setpoints go to the [`BasePlant`]. With
//!    `steering.hold_command_while_reorienting` (default on) the command that started a
//!    reorientation is held until the wheels have arrived: the steering controller re-picks
//!    its targets every step, and a wheel whose rolling line sits at the edge of its
//!    steering range (75° on IRL-1) flips between two targets π apart as the guide's
//!    command jitters, so it would never arrive.
//! 5. **Plants** step, the [`SimClock`] advances, metrics and end conditions are updated and
//!    a [`Snapshot`] goes to the observer.
//!
//! The world does not push back: a robot that hits a wall goes through it, and the event is
//! counted as a collision onset ([`RunSummary::collisions`]). Everything random is seeded
//! from the scenario's seed, there is no wall-clock or hash-map iteration anywhere in the
//! loop, so the same scenario and seed give a bit-identical trace.

use handguide_control::estimator::{Estimator, ForceEstimate};
use handguide_control::guidance::{
    AdmittanceParams, ArmGuidanceInput, Guidance, GuidanceConfig, Twist2, TwistLimits,
    VelocityMapping,
};
use handguide_control::impedance::ImpedanceController;
use handguide_control::kinematics::{ArmModel, MAX_DOF};
use handguide_control::steering::{
    SteeringConfig, SteeringController, SteeringGeometry, SteeringOutput, SteeringState,
};
use handguide_protocol::robot::ArmSide;
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::arm_plant::ArmPlant;
use crate::base_plant::{BasePlant, WheelActual, WheelCommand};
use crate::clock::{Clock, SimClock};
use crate::hardware::{ControlCounts, OperatorState, Physics, gripper_in_world};
use crate::scenario::{Fault, MappingSpec, Rates, Scenario};
use crate::world::{Clearance, Pose2, World};

/// Radius of the gripper disc used for the arm clearance.
pub const GRIPPER_RADIUS_M: f64 = 0.05;
/// Radius of the elbow and forearm discs used for the arm clearance.
pub const FOREARM_RADIUS_M: f64 = 0.04;

/// A runner that could not be built.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The scenario asks for something the built-in runner does not simulate.
    #[error(
        "scenario field `{field}` (kind = {kind:?}) is not supported by the built-in runner: {reason}"
    )]
    Unsupported {
        /// Dotted field, e.g. `faults[0]`.
        field: String,
        /// The fault or option kind.
        kind: &'static str,
        /// Why.
        reason: &'static str,
    },
    /// A component refused its configuration.
    #[error("cannot set up the {what}: {message}")]
    Setup {
        /// Which component (`left arm plant`, `guidance`, ...).
        what: String,
        /// Its error.
        message: String,
    },
}

/// A planar pose for reports.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseSummary {
    /// x in the world.
    pub x_m: f64,
    /// y in the world.
    pub y_m: f64,
    /// Heading.
    pub yaw_rad: f64,
}

impl From<Pose2> for PoseSummary {
    fn from(p: Pose2) -> Self {
        PoseSummary {
            x_m: p.x_m,
            y_m: p.y_m,
            yaw_rad: p.yaw_rad,
        }
    }
}

/// When the robot's centre first entered a region listed in the end conditions.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Visit {
    /// Region name.
    pub region: String,
    /// Simulated time of entry.
    pub t_s: f64,
}

/// Why a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    /// Every end condition held.
    Completed,
    /// `duration_s` ran out first.
    Timeout,
}

/// The metrics of one run (serialised as JSON by the CLI).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSummary {
    /// Scenario name.
    pub scenario: String,
    /// Seed of the run.
    pub seed: u64,
    /// `guide`, `gamepad` or `scripted`.
    pub operator: String,
    /// The end conditions held before `duration_s` (always true for a time-only scenario).
    pub completed: bool,
    /// Why it ended.
    pub end_reason: EndReason,
    /// Simulated time at the end (the completion time when completed).
    pub duration_s: f64,
    /// Physics steps taken.
    pub sim_steps: u64,
    /// Times the wheels had to stop while moving to reorient.
    pub reorientation_stops: u64,
    /// Entries into reorientation, from standstill too.
    pub reorientations: u64,
    /// Onsets of contact between the robot (chassis or arms) and a wall.
    pub collisions: u64,
    /// Onsets of contact between the chassis alone and a wall.
    pub footprint_collisions: u64,
    /// Simulated time spent in contact.
    pub time_in_collision_s: f64,
    /// Smallest clearance of the chassis footprint.
    pub min_clearance_m: f64,
    /// Smallest clearance counting the arms (elbows, forearms, grippers as discs).
    pub min_clearance_with_arms_m: f64,
    /// Largest force the operator applied at one gripper, N: the maximum over the physics
    /// steps of `F(t) = max(|f_left(t)|, |f_right(t)|)` (0 at a step where no gripper is
    /// held).
    pub peak_force_n: f64,
    /// Largest force magnitude the estimator reported at one gripper, N (the controller's
    /// estimates; in a node run, the guide node's valid `arm_wrench` messages, each held
    /// until the next). In `paper` mode it reads an axial pull at about a third of its size.
    pub peak_estimated_force_n: f64,
    /// Mean over the physics steps of the same `F(t)` as `peak_force_n` (so never above
    /// it), N: steps without any applied force count as 0.
    pub mean_force_n: f64,
    /// Distance travelled by the base centre.
    pub path_length_m: f64,
    /// `path_length_m / duration_s`.
    pub mean_speed_mps: f64,
    /// Highest planar speed of the base.
    pub peak_speed_mps: f64,
    /// Where the robot ended.
    pub final_pose: PoseSummary,
    /// Guidance steps at which an arm's estimate was unusable (singular pose or faulted
    /// reading), summed over both arms.
    pub estimator_invalid_count: u64,
    /// Base commands lost to a `command_loss` fault.
    pub commands_lost: u64,
    /// Base control steps at which the command watchdog commanded zero.
    pub watchdog_zero_steps: u64,
    /// RMS wheel slip of the base plant over the run.
    pub slip_rms_mps: f64,
    /// Regions of the end conditions, when first entered.
    pub visits: Vec<Visit>,
    /// Operator progress at the end (fraction of its path or script, 0..1).
    pub operator_progress: f64,
}

/// The state after one physics step, for observers (plots, visualisers, trace hashes).
#[derive(Debug, Clone, Copy)]
pub struct Snapshot<'a> {
    /// Physics steps taken.
    pub step: u64,
    /// Simulated time (ns).
    pub t_ns: u64,
    /// Simulated time (s).
    pub t_s: f64,
    /// Base pose in the world.
    pub pose: Pose2,
    /// Actual base twist in `{B}`.
    pub body_twist: Twist2,
    /// Twist the base controller is executing (after loss and watchdog).
    pub twist_cmd: Twist2,
    /// Twist guidance (or the gamepad) last produced.
    pub twist_requested: Twist2,
    /// Wheel states of the base plant.
    pub wheels: &'a [WheelActual; 4],
    /// Steering state machine.
    pub steering_state: SteeringState,
    /// Reorientation stops so far.
    pub reorientation_stops: u64,
    /// Joint angles `[left, right]`.
    pub q_rad: [&'a [f64]; 2],
    /// Gripper positions in the world `[left, right]`.
    pub gripper_world_m: [Vector3<f64>; 2],
    /// Force the operator applies, world frame (`None`: not held).
    pub force_world_n: [Option<Vector3<f64>>; 2],
    /// The same force in `{B}`.
    pub force_base_n: [Option<Vector3<f64>>; 2],
    /// Latest estimate of the hand force in `{B}` (zero when invalid).
    pub estimated_force_base_n: [Vector3<f64>; 2],
    /// Chassis clearance.
    pub footprint_clearance: Clearance,
    /// Clearance with the arms.
    pub robot_clearance: Clearance,
    /// Operator progress (0..1).
    pub operator_progress: f64,
}

struct ArmSlot {
    impedance: ImpedanceController,
    estimator: Estimator,
    tau: [f64; MAX_DOF],
    q_meas: [f64; MAX_DOF],
    qd_meas: [f64; MAX_DOF],
    estimate: Option<ForceEstimate>,
}

struct FaultState {
    command_loss: Vec<(f64, f64)>,
    joint_noise_std_rad: f64,
    sensor_fault: [Vec<(f64, f64)>; 2],
}

impl FaultState {
    fn in_window(windows: &[(f64, f64)], t: f64) -> bool {
        windows.iter().any(|&(a, b)| t >= a && t < b)
    }
}

fn setup(what: impl Into<String>) -> impl FnOnce(String) -> RunError {
    let what = what.into();
    move |message| RunError::Setup { what, message }
}

/// Runs one scenario. Build with [`Runner::new`], then [`Runner::run`] (or
/// [`Runner::run_with`] to watch every step, or [`Runner::step`] by hand).
pub struct Runner {
    phys: Physics,
    arm_div: u64,
    base_div: u64,
    arms: [ArmSlot; 2],
    steering: SteeringController,
    steering_out: Option<SteeringOutput>,
    guidance: Guidance,
    twist_limits: TwistLimits,
    twist_requested: Twist2,
    delivered: Option<(Twist2, u64)>,
    twist_cmd: Twist2,
    latched: Option<Twist2>,
    hold_while_reorienting: bool,
    command_timeout_ns: u64,
    faults: FaultState,
    rng: ChaCha8Rng,
}

/// Physics-rate timing split of [`Runner::step`] measured by [`Runner::step_timed`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepTimes {
    /// Operator model (people) and force routing.
    pub operator_ns: u64,
    /// Impedance control, estimation, guidance and steering (the control core).
    pub controller_ns: u64,
    /// Arm and base plant integration.
    pub plants_ns: u64,
    /// Clearance, metrics and end conditions.
    pub metrics_ns: u64,
}

impl StepTimes {
    /// Sum of the parts.
    pub fn total_ns(&self) -> u64 {
        self.operator_ns + self.controller_ns + self.plants_ns + self.metrics_ns
    }

    fn add(&mut self, o: &StepTimes) {
        self.operator_ns += o.operator_ns;
        self.controller_ns += o.controller_ns;
        self.plants_ns += o.plants_ns;
        self.metrics_ns += o.metrics_ns;
    }
}

/// A standard normal draw (Box-Muller), so that only `rand` is needed.
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

impl Runner {
    /// Builds the plants, the controller and the operator of `scenario`. Faults the built-in
    /// runner cannot simulate are refused ([`RunError::Unsupported`]).
    pub fn new(scenario: &Scenario) -> Result<Runner, RunError> {
        if let Some((field, kind, reason)) = scenario.unsupported_fault() {
            return Err(RunError::Unsupported {
                field,
                kind,
                reason,
            });
        }
        let robot = &scenario.robot;
        let file = &scenario.file;
        let rates = file.rates;
        let phys = Physics::new(scenario)?;

        let make_arm = |side: ArmSide| -> Result<ArmSlot, RunError> {
            let desc = robot.arms.get(side);
            let what = |w: &str| format!("{side} arm {w}");
            let model = ArmModel::new(desc, robot.gravity_mps2)
                .map_err(|e| setup(what("model"))(e.to_string()))?;
            let mut impedance = ImpedanceController::new(model);
            for (j, q) in scenario.arm_home_rad.iter().enumerate() {
                impedance
                    .set_reference_rad(j, *q)
                    .map_err(|e| setup(what("impedance controller"))(e.to_string()))?;
            }
            let mut estimator = Estimator::new(desc, robot.gravity_mps2, &robot.guidance)
                .map_err(|e| setup(what("estimator"))(e.to_string()))?;
            estimator
                .set_reference_rad(&scenario.arm_home_rad)
                .map_err(|e| setup(what("estimator"))(e.to_string()))?;
            estimator.set_mode(file.estimator_mode.mode());
            let dof = desc.joints.len();
            let mut q_meas = [0.0; MAX_DOF];
            q_meas[..dof].copy_from_slice(&scenario.arm_home_rad);
            Ok(ArmSlot {
                impedance,
                estimator,
                tau: [0.0; MAX_DOF],
                q_meas,
                qd_meas: [0.0; MAX_DOF],
                estimate: None,
            })
        };
        let arms = [make_arm(ArmSide::Left)?, make_arm(ArmSide::Right)?];

        let wheels = phys.wheels;
        let geometry = SteeringGeometry::from_description(&robot.base)
            .map_err(|e| setup("steering geometry")(e.to_string()))?;
        let steering_cfg = SteeringConfig {
            slow_until_aligned_rad: if file.steering.slow_until_aligned {
                SteeringConfig::default().slow_until_aligned_rad
            } else {
                None
            },
            compensate_steer_rate: file.steering.compensate_steer_rate,
            ..SteeringConfig::default()
        };
        let headings =
            std::array::from_fn(|i| geometry.wheels()[i].clamp_steer(wheels[i].steer_rad));
        let steering = SteeringController::with_headings(geometry, steering_cfg, headings)
            .map_err(|e| setup("steering controller")(e.to_string()))?;

        let opts = &file.guidance;
        let mut cfg = GuidanceConfig::from_description(&robot.guidance, &robot.limits)
            .map_err(|e| setup("guidance")(e.to_string()))?;
        if let Some(k) = opts.k_f_m_per_ns {
            cfg.k_f_m_per_ns = k;
        }
        if let Some(k) = opts.k_tau_rad_per_nms {
            cfg.k_tau_rad_per_nms = k;
        }
        if !opts.min_turning_radius {
            cfg.limits.min_turning_radius_m = None;
        }
        if !opts.icr_zone {
            cfg.limits.icr_zone_ratio = None;
        }
        if !opts.spin {
            cfg.spin_tilt_threshold_rad = None;
        }
        if opts.mapping == MappingSpec::Admittance {
            cfg.mapping = VelocityMapping::Admittance(
                AdmittanceParams::matching_linear(
                    opts.admittance_mass_kg,
                    opts.admittance_yaw_inertia_kgm2,
                    cfg.k_f_m_per_ns,
                    cfg.k_tau_rad_per_nms,
                )
                .map_err(|e| setup("guidance")(e.to_string()))?,
            );
        }
        let twist_limits = cfg.limits;
        let guidance = Guidance::new(cfg).map_err(|e| setup("guidance")(e.to_string()))?;

        let mut faults = FaultState {
            command_loss: Vec::new(),
            joint_noise_std_rad: 0.0,
            sensor_fault: [Vec::new(), Vec::new()],
        };
        for f in &file.faults {
            match *f {
                Fault::CommandLoss { start_s, end_s } => faults.command_loss.push((start_s, end_s)),
                Fault::JointNoise { std_rad } => {
                    faults.joint_noise_std_rad = faults.joint_noise_std_rad.hypot(std_rad)
                }
                Fault::ArmSensorFault {
                    arm,
                    start_s,
                    end_s,
                } => faults.sensor_fault[arm as usize].push((start_s, end_s)),
                Fault::CanDrop { .. } | Fault::DeviceSilent { .. } | Fault::DeviceBusOff { .. } => {
                }
            }
        }

        let mut runner = Runner {
            arm_div: rates.divider(rates.arm_control_hz),
            base_div: rates.divider(rates.base_control_hz),
            phys,
            arms,
            steering,
            steering_out: None,
            guidance,
            twist_limits,
            twist_requested: Twist2::ZERO,
            delivered: None,
            twist_cmd: Twist2::ZERO,
            latched: None,
            hold_while_reorienting: file.steering.hold_command_while_reorienting,
            command_timeout_ns: (file.steering.command_timeout_s * 1e9).round() as u64,
            faults,
            rng: ChaCha8Rng::seed_from_u64(scenario.seed ^ 0x6a09_e667_f3bc_c908),
        };
        runner.phys.update_metrics(runner.estimated_norms());
        Ok(runner)
    }

    /// Simulated time now.
    pub fn now_ns(&self) -> u64 {
        self.phys.clock.now_ns()
    }

    /// The simulator's clock.
    pub fn clock(&self) -> &SimClock {
        &self.phys.clock
    }

    /// The world.
    pub fn world(&self) -> &World {
        &self.phys.world
    }

    /// The base plant.
    pub fn base(&self) -> &BasePlant {
        &self.phys.base
    }

    /// The arm plant of `side`.
    pub fn arm(&self, side: ArmSide) -> &ArmPlant {
        &self.phys.arms[side as usize].plant
    }

    /// `Some` once the run has ended.
    pub fn finished(&self) -> Option<EndReason> {
        self.phys.finished
    }

    /// Physics step period.
    pub fn dt_s(&self) -> f64 {
        self.phys.dt_s
    }

    /// The rates in use.
    pub fn rates(&self) -> Rates {
        self.phys.rates
    }

    fn estimated_norms(&self) -> [Option<f64>; 2] {
        [0, 1].map(|i| {
            self.arms[i]
                .estimate
                .as_ref()
                .map(|e| e.hand_force_n.norm())
        })
    }

    fn counts(&self) -> ControlCounts {
        ControlCounts {
            reorientation_stops: self.steering.reorientation_stops(),
            reorientations: self.steering.reorientations(),
        }
    }

    /// Plays the whole scenario and returns its metrics.
    pub fn run(&mut self) -> RunSummary {
        while self.phys.finished.is_none() {
            self.step();
        }
        self.summary()
    }

    /// Plays the whole scenario, calling `observer` after every physics step.
    pub fn run_with(&mut self, observer: &mut dyn FnMut(&Snapshot)) -> RunSummary {
        while self.phys.finished.is_none() {
            self.step();
            observer(&self.snapshot());
        }
        self.summary()
    }

    /// One physics step (does nothing once the run has ended). Returns whether the run goes
    /// on.
    pub fn step(&mut self) -> bool {
        if self.phys.finished.is_some() {
            return false;
        }
        self.operator_phase();
        self.control_phase();
        self.phys.plant_phase();
        self.phys.clock.advance();
        self.phys.update_metrics(self.estimated_norms());
        self.phys.finished.is_none()
    }

    /// [`Runner::step`] with the wall time of each phase (for the benchmark).
    pub fn step_timed(&mut self, times: &mut StepTimes) -> bool {
        if self.phys.finished.is_some() {
            return false;
        }
        let t0 = std::time::Instant::now();
        self.operator_phase();
        let t1 = std::time::Instant::now();
        self.control_phase();
        let t2 = std::time::Instant::now();
        self.phys.plant_phase();
        let t3 = std::time::Instant::now();
        self.phys.clock.advance();
        self.phys.update_metrics(self.estimated_norms());
        let t4 = std::time::Instant::now();
        let ns = |a: std::time::Instant, b: std::time::Instant| {
            u64::try_from((b - a).as_nanos()).unwrap_or(u64::MAX)
        };
        times.add(&StepTimes {
            operator_ns: ns(t0, t1),
            controller_ns: ns(t1, t2),
            plants_ns: ns(t2, t3),
            metrics_ns: ns(t3, t4),
        });
        self.phys.finished.is_none()
    }

    fn operator_phase(&mut self) {
        if let Some(raw) = self.phys.operator_phase() {
            // A pure stick rotation is a deliberate on-the-spot turn: the turning radius
            // limit (which would forbid it) does not apply, as for spin mode.
            let spin = raw.linear_speed_mps() < 1e-3 && raw.yaw_radps != 0.0;
            self.twist_requested = self.twist_limits.apply(raw, spin).0;
        }
    }

    fn control_phase(&mut self) {
        let k = self.phys.clock.steps();
        let t_s = self.phys.clock.now_s();
        let t_ns = self.phys.clock.now_ns();
        if k.is_multiple_of(self.arm_div) {
            let std = self.faults.joint_noise_std_rad;
            for (i, (arm, body)) in self
                .arms
                .iter_mut()
                .zip(self.phys.arms.iter_mut())
                .enumerate()
            {
                let dof = body.dof;
                let faulted = FaultState::in_window(&self.faults.sensor_fault[i], t_s);
                for j in 0..dof {
                    let noise = if std > 0.0 {
                        std * normal(&mut self.rng)
                    } else {
                        0.0
                    };
                    arm.q_meas[j] = if faulted {
                        f64::NAN
                    } else {
                        body.plant.q_rad()[j] + noise
                    };
                    arm.qd_meas[j] = body.plant.qd_radps()[j];
                }
                // On a faulted reading the controller zeroes every torque itself.
                let _ = arm.impedance.torques_into(
                    &arm.q_meas[..dof],
                    &arm.qd_meas[..dof],
                    &mut arm.tau[..dof],
                );
                if body.plant.set_torque_command_nm(&arm.tau[..dof]).is_err() {
                    arm.tau = [0.0; MAX_DOF];
                    let _ = body.plant.set_torque_command_nm(&arm.tau[..dof]);
                }
            }
        }
        if k.is_multiple_of(self.phys.guide_div) {
            if !matches!(self.phys.operator, OperatorState::Gamepad { .. }) {
                let mut inputs = [ArmGuidanceInput::INVALID; 2];
                for ((arm, body), input) in self
                    .arms
                    .iter_mut()
                    .zip(&self.phys.arms)
                    .zip(inputs.iter_mut())
                {
                    arm.estimate = arm.estimator.estimate(&arm.q_meas[..body.dof]).ok();
                    match &arm.estimate {
                        Some(e) => {
                            if !e.is_valid() {
                                self.phys.metrics.estimator_invalid_count += 1;
                            }
                            *input = e.guidance_input();
                        }
                        None => self.phys.metrics.estimator_invalid_count += 1,
                    }
                }
                let dt = self.phys.dt_s * self.phys.guide_div as f64;
                self.twist_requested = self.guidance.step(&inputs, dt).twist;
            }
            if FaultState::in_window(&self.faults.command_loss, t_s) {
                self.phys.metrics.commands_lost += 1;
            } else {
                self.delivered = Some((self.twist_requested, t_ns));
            }
        }
        if k.is_multiple_of(self.base_div) {
            self.twist_cmd = match self.delivered {
                Some((tw, at)) if t_ns.saturating_sub(at) <= self.command_timeout_ns => tw,
                Some(_) => {
                    self.phys.metrics.watchdog_zero_steps += 1;
                    Twist2::ZERO
                }
                None => Twist2::ZERO,
            };
            if self.hold_while_reorienting {
                match (self.steering.state(), self.latched) {
                    (SteeringState::Reorienting, Some(l)) => self.twist_cmd = l,
                    (SteeringState::Reorienting, None) => self.latched = Some(self.twist_cmd),
                    _ => self.latched = None,
                }
            }
            let dt = self.phys.dt_s * self.base_div as f64;
            let out = self.steering.step(&self.twist_cmd, dt);
            if self.hold_while_reorienting
                && out.state == SteeringState::Reorienting
                && self.latched.is_none()
            {
                self.latched = Some(self.twist_cmd);
            }
            let cmds = out.wheels.map(|w| WheelCommand {
                steer_rad: w.steer_rad,
                drive_mps: w.drive_mps,
            });
            self.phys.base.set_wheel_commands(&cmds);
            self.steering_out = Some(out);
        }
    }

    /// The state now.
    pub fn snapshot(&self) -> Snapshot<'_> {
        let pose = self.phys.base.pose();
        let grip = |i: usize| gripper_in_world(&pose, &self.phys.arms[i].plant.hand_in_base_m());
        let est = |i: usize| {
            self.arms[i]
                .estimate
                .as_ref()
                .map_or_else(Vector3::zeros, |e| e.hand_force_n)
        };
        Snapshot {
            step: self.phys.clock.steps(),
            t_ns: self.phys.clock.now_ns(),
            t_s: self.phys.clock.now_s(),
            pose,
            body_twist: self.phys.base.body_twist(),
            twist_cmd: self.twist_cmd,
            twist_requested: self.twist_requested,
            wheels: &self.phys.wheels,
            steering_state: self.steering.state(),
            reorientation_stops: self.steering.reorientation_stops(),
            q_rad: [
                self.phys.arms[0].plant.q_rad(),
                self.phys.arms[1].plant.q_rad(),
            ],
            gripper_world_m: [grip(0), grip(1)],
            force_world_n: self.phys.force_world,
            force_base_n: self.phys.force_base,
            estimated_force_base_n: [est(0), est(1)],
            footprint_clearance: self.phys.last_footprint_clearance,
            robot_clearance: self.phys.last_robot_clearance,
            operator_progress: self.phys.operator_progress(),
        }
    }

    /// The metrics so far.
    pub fn summary(&self) -> RunSummary {
        self.phys.summary(self.counts())
    }
}

impl RunSummary {
    /// A few human-readable lines.
    pub fn to_text(&self) -> String {
        let status = if self.completed {
            "completed"
        } else {
            "NOT completed (timeout)"
        };
        let visits: Vec<String> = self
            .visits
            .iter()
            .map(|v| format!("{} at {:.1} s", v.region, v.t_s))
            .collect();
        format!(
            "scenario {} (seed {}, {} operator): {status} in {:.2} s simulated ({} steps)\n\
             visits:               {}\n\
             reorientation stops:  {} ({} reorientations)\n\
             collisions:           {} (chassis {}), {:.3} s in contact\n\
             min clearance:        {:.3} m chassis, {:.3} m with arms\n\
             peak force:           {:.1} N applied, {:.1} N estimated (mean {:.1} N)\n\
             path length:          {:.2} m, mean speed {:.3} m/s, peak {:.3} m/s\n\
             final pose:           x {:.3} m, y {:.3} m, yaw {:.3} rad\n\
             estimator invalid:    {}   commands lost: {}   slip rms: {:.4} m/s",
            self.scenario,
            self.seed,
            self.operator,
            self.duration_s,
            self.sim_steps,
            if visits.is_empty() {
                "-".to_string()
            } else {
                visits.join(", ")
            },
            self.reorientation_stops,
            self.reorientations,
            self.collisions,
            self.footprint_collisions,
            self.time_in_collision_s,
            self.min_clearance_m,
            self.min_clearance_with_arms_m,
            self.peak_force_n,
            self.peak_estimated_force_n,
            self.mean_force_n,
            self.path_length_m,
            self.mean_speed_mps,
            self.peak_speed_mps,
            self.final_pose.x_m,
            self.final_pose.y_m,
            self.final_pose.yaw_rad,
            self.estimator_invalid_count,
            self.commands_lost,
            self.slip_rms_mps,
        )
    }
}

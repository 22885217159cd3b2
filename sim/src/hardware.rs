//! The simulated hardware: the physical world of a scenario (walls, both arm plants, the
//! base plant, the operator, the metrics) driven by the CAN device emulators on the one
//! simulated bus. The controllers are the node cores on the other side of the bus: in
//! process ([`Runner`](crate::runner::Runner)) or the real nodes over Zenoh (the sim node).
//! Either way the same [`SimHardware`] computes the same [`RunSummary`] from the physics and
//! from the typed messages the nodes publish ([`SimHardware::observe_wrench`],
//! [`SimHardware::observe_base_state`]).
//!
//! # One [`SimHardware::step`] (1 ms by default)
//!
//! 1. Faults: `device_silent` windows silence (or revive) a device's transmitter;
//!    `device_bus_off` puts a device's controller bus-off (and back, with `until_s`).
//! 2. Operator: forces at the grippers (guide, script), or, at the operator rate, the
//!    gamepad's input events as a real F710 would send them (taken with
//!    [`SimHardware::take_gamepad_events`]; a teleop node maps them).
//! 3. Devices: the bus runs to now; every emulator gets the frames that reached it (the
//!    hosts' frames queued with [`SimHardware::transmit`]) and queues its feedback and
//!    heartbeats; the hosts' bus nodes collect what reached them
//!    ([`SimHardware::take_received`]).
//! 4. Actuation: each joint module's power-stage torque goes to its arm plant; each wheel
//!    module's setpoint to the base plant.
//! 5. Plants step, the measurements go back to the emulators (with `joint_noise` on the
//!    joint positions, non-finite readings in an `arm_sensor_fault` window), the clock
//!    advances, metrics.
//!
//! One physical bus: IRL-1 has a single 1 Mbps bus shared by the torso and base computers.
//! Each host name given to [`SimHardware::new`] is a controller of its own on that one bus
//! (so each host also sees the other's frames, as on the robot). `can_drop` is the bus's
//! drop probability (seeded from the scenario's seed); `device_silent` silences one
//! module's transmitter for a window. `command_loss` is a fault of the network between the
//! nodes, not of the hardware: [`SimHardware::command_loss`] says when it applies and the
//! transport (the in-process runner) drops the commands.

use handguide_control::kinematics::ArmModel;
use handguide_protocol::can::{CanFrame, NodeId as CanNodeId};
use handguide_protocol::msg::{ArmWrench, BaseState, InputEvent, SteeringMode};
use handguide_protocol::robot::{ArmSide, Footprint, JointRole};
use nalgebra::{Point2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::arm_plant::{ArmPlant, ArmPlantParams, ExternalForce};
use crate::base_plant::{BasePlant, WheelActual, WheelCommand};
use crate::canbus::{BusConfig, BusStats, CanBus, FaultConfig, NodeId as BusNode, StampedFrame};
use crate::clock::{Clock, StepClock};
use crate::devices::{DeviceSet, DeviceSetConfig, JointSensors, WheelSensors};
use crate::people::{
    GamepadOperator, GamepadState, Grip, Guide, HandMove, ScriptedForces, SimulatedF710,
};
use crate::scenario::{EndConditions, Fault, Operator, Rates, Scenario, StickSegment};
use crate::smoothness::{SAMPLE_PERIOD_S, TwistSamples};
use crate::summary::{
    EndReason, FOREARM_RADIUS_M, GRIPPER_RADIUS_M, RunError, RunSummary, Visit, WHEEL_WIDTH_M,
};
use crate::world::{BodyCircle, Clearance, ConvexPolygon, Pose2, World};

fn setup(what: impl Into<String>) -> impl FnOnce(String) -> RunError {
    let what = what.into();
    move |message| RunError::Setup { what, message }
}

pub(crate) struct ArmBody {
    pub(crate) plant: ArmPlant,
    pub(crate) elbow: usize,
    pub(crate) dof: usize,
}

pub(crate) enum OperatorState {
    Guide(Box<Guide>),
    Gamepad(Box<GamepadOperator>),
    Scripted {
        forces: ScriptedForces,
        end_s: f64,
        /// The hand's grip, and where in `{B}` each hand took its gripper (while a segment
        /// or a move acts on it), m.
        grip: Option<(Grip, [Option<Vector3<f64>>; 2])>,
        /// The hand's moves of the grippers.
        moves: Vec<HandMove>,
    },
    Sticks {
        segments: Vec<StickSegment>,
        end_s: f64,
    },
}

#[derive(Default)]
pub(crate) struct Metrics {
    pub(crate) collisions: u64,
    pub(crate) footprint_collisions: u64,
    pub(crate) in_collision: bool,
    pub(crate) footprint_in_collision: bool,
    pub(crate) collision_steps: u64,
    pub(crate) min_clearance_m: f64,
    pub(crate) min_clearance_with_arms_m: f64,
    pub(crate) peak_force_n: f64,
    pub(crate) peak_estimated_force_n: f64,
    /// Sum over the steps of the larger applied gripper force, N (for `mean_force_n`).
    pub(crate) force_sum_n: f64,
    /// Per gripper (left, right): the largest applied force and the sum over the steps.
    pub(crate) peak_gripper_force_n: [f64; 2],
    pub(crate) gripper_force_sum_n: [f64; 2],
    /// Yaw turned while the centre moved slower than [`ON_SPOT_SPEED_MPS`].
    pub(crate) on_spot_turn_rad: f64,
    pub(crate) peak_speed_mps: f64,
    pub(crate) estimator_invalid_count: u64,
    pub(crate) commands_lost: u64,
    /// The base's own count, from its latest `BaseState`.
    pub(crate) reorientation_stops: u64,
    /// The base's latest `BaseState` says it is reorienting.
    pub(crate) reorienting: bool,
    pub(crate) reorienting_steps: u64,
    /// The guide's latest valid estimate at each gripper, N.
    pub(crate) estimated_force_n: [Option<f64>; 2],
    /// The executed twist at 100 Hz, for the smoothness metrics.
    pub(crate) twist_samples: TwistSamples,
}

/// Hand point of one arm in the world.
pub(crate) fn gripper_in_world(pose: &Pose2, hand_b: &Vector3<f64>) -> Vector3<f64> {
    let p = pose.world_from_body(Point2::new(hand_b.x, hand_b.y));
    Vector3::new(p.x, p.y, hand_b.z)
}

fn rotate_to_world(pose: &Pose2, v_b: &Vector3<f64>) -> Vector3<f64> {
    let (s, c) = pose.yaw_rad.sin_cos();
    Vector3::new(c * v_b.x - s * v_b.y, s * v_b.x + c * v_b.y, v_b.z)
}

const NO_CLEARANCE: Clearance = Clearance {
    distance_m: f64::INFINITY,
    wall: None,
    robot_point: Point2::new(0.0, 0.0),
    wall_point: Point2::new(0.0, 0.0),
};

/// The physical side of a run: world, plants, operator, clock, metrics and end conditions.
pub(crate) struct Physics {
    pub(crate) name: String,
    pub(crate) seed: u64,
    pub(crate) operator_kind: &'static str,
    pub(crate) rates: Rates,
    pub(crate) dt_s: f64,
    pub(crate) duration_ns: u64,
    pub(crate) operator_div: u64,
    pub(crate) clock: StepClock,
    pub(crate) world: World,
    pub(crate) footprint: Footprint,
    pub(crate) arms: [ArmBody; 2],
    pub(crate) base: BasePlant,
    pub(crate) wheels: [WheelActual; 4],
    pub(crate) operator: OperatorState,
    pub(crate) force_world: [Option<Vector3<f64>>; 2],
    pub(crate) force_base: [Option<Vector3<f64>>; 2],
    pub(crate) end: EndConditions,
    pub(crate) visits: Vec<Visit>,
    pub(crate) metrics: Metrics,
    pub(crate) last_footprint_clearance: Clearance,
    pub(crate) last_robot_clearance: Clearance,
    pub(crate) finished: Option<EndReason>,
    pub(crate) circles: Vec<BodyCircle>,
    /// Each wheel's outline, length (its diameter) by width, in the description's order.
    pub(crate) wheel_size_m: [[f64; 2]; 4],
    /// Furthest any point of a wheel can be outside the footprint: beyond this chassis
    /// clearance the wheels cannot touch a wall, and their outlines are not checked.
    pub(crate) wheel_reach_m: f64,
}

/// Clearance of the chassis at `pose`: its footprint and, when a wall is within `reach_m` of
/// it, each wheel's outline (`size_m`: length along the rolling direction by width) centred
/// on its contact point and turned by its steering angle.
pub(crate) fn chassis_clearance(
    world: &World,
    footprint: &Footprint,
    pose: &Pose2,
    wheels: &[WheelActual; 4],
    size_m: &[[f64; 2]; 4],
    reach_m: f64,
) -> Clearance {
    let mut c = world.footprint_clearance(footprint, pose);
    if c.distance_m <= reach_m {
        for (w, size) in wheels.iter().zip(size_m) {
            let centre = pose.world_from_body(Point2::from(w.contact_in_base_m));
            let outline = ConvexPolygon::rectangle(centre, *size, pose.yaw_rad + w.steer_rad);
            c = world.polygon_clearance_nearer(&outline, c);
        }
    }
    c
}

/// Below this planar speed of the base centre a rotation counts as turning on the spot.
pub const ON_SPOT_SPEED_MPS: f64 = 0.03;

/// Distance from a body-frame point to the footprint rectangle (0 inside it).
fn outside_footprint_m(fp: &Footprint, p: Point2<f64>) -> f64 {
    let dx = (fp.x_min_m - p.x).max(0.0).max(p.x - fp.x_max_m);
    let dy = (fp.y_min_m - p.y).max(0.0).max(p.y - fp.y_max_m);
    dx.hypot(dy)
}

impl Physics {
    /// Plants, world and operator of `scenario` (faults are the caller's business).
    pub(crate) fn new(scenario: &Scenario) -> Result<Physics, RunError> {
        let robot = &scenario.robot;
        let file = &scenario.file;
        let rates = file.rates;
        let clock = StepClock::with_rate_hz(rates.physics_hz).map_err(|e| RunError::Setup {
            what: "clock".into(),
            message: e.to_string(),
        })?;
        let make_arm = |side: ArmSide| -> Result<ArmBody, RunError> {
            let desc = robot.arms.get(side);
            let model = ArmModel::new(desc, robot.gravity_mps2)
                .map_err(|e| setup(format!("{side} arm model"))(e.to_string()))?;
            let plant = ArmPlant::new(model, ArmPlantParams::default(), &scenario.arm_home_rad)
                .map_err(|e| setup(format!("{side} arm plant"))(e.to_string()))?;
            let dof = desc.joints.len();
            Ok(ArmBody {
                plant,
                elbow: desc.joint_index(JointRole::Elbow).unwrap_or(dof - 1),
                dof,
            })
        };
        let arms = [make_arm(ArmSide::Left)?, make_arm(ArmSide::Right)?];
        let base = BasePlant::new(&robot.base, scenario.start)
            .map_err(|e| setup("base plant")(e.to_string()))?;
        let wheels = base.wheels();

        let path_points = |name: &str| -> Result<Vec<Point2<f64>>, RunError> {
            scenario
                .world
                .path(name)
                .map(|p| p.points().collect())
                .ok_or_else(|| setup("operator")(format!("the world has no path {name:?}")))
        };
        let operator = match &scenario.operator {
            Operator::Guide { hold, path, params } => OperatorState::Guide(Box::new(
                Guide::new(*params, path_points(path)?, *hold, scenario.seed)
                    .map_err(|e| setup("guide")(e.to_string()))?
                    .slow_at_passages(|p, heading_rad| scenario.world.free_width_m(p, heading_rad)),
            )),
            Operator::Gamepad { path, params } => OperatorState::Gamepad(Box::new(
                GamepadOperator::new(*params, path_points(path)?, scenario.seed)
                    .map_err(|e| setup("gamepad operator")(e.to_string()))?,
            )),
            Operator::Sticks { segments } => OperatorState::Sticks {
                end_s: segments.iter().map(|s| s.end_s).fold(0.0, f64::max),
                segments: segments.clone(),
            },
            Operator::Scripted {
                segments,
                grip,
                moves,
            } => OperatorState::Scripted {
                grip: grip.map(|g| (g, [None; 2])),
                moves: moves.clone(),
                end_s: segments
                    .iter()
                    .map(|s| s.end_s)
                    .chain(moves.iter().map(|m| m.end_s))
                    .fold(0.0, f64::max),
                forces: ScriptedForces::new(segments.clone())
                    .map_err(|e| setup("scripted forces")(e.to_string()))?,
            },
        };
        let dt_s = clock.step_s();
        Ok(Physics {
            name: file.name.clone(),
            seed: scenario.seed,
            operator_kind: scenario.operator.kind(),
            rates,
            dt_s,
            duration_ns: (file.duration_s * 1e9).round().min(u64::MAX as f64) as u64,
            operator_div: rates.divider(rates.operator_hz),
            clock,
            world: scenario.world.clone(),
            footprint: robot.base.footprint,
            arms,
            base,
            wheels,
            operator,
            force_world: [None; 2],
            force_base: [None; 2],
            end: file.end.clone(),
            visits: Vec::new(),
            metrics: Metrics {
                min_clearance_m: f64::INFINITY,
                min_clearance_with_arms_m: f64::INFINITY,
                twist_samples: TwistSamples::new((SAMPLE_PERIOD_S / dt_s).round() as u64),
                ..Metrics::default()
            },
            last_footprint_clearance: NO_CLEARANCE,
            last_robot_clearance: NO_CLEARANCE,
            finished: None,
            circles: Vec::with_capacity(6),
            wheel_size_m: std::array::from_fn(|i| {
                [2.0 * robot.base.wheels[i].radius_m, WHEEL_WIDTH_M]
            }),
            wheel_reach_m: robot
                .base
                .wheels
                .iter()
                .map(|w| {
                    let axis = Point2::new(w.steer_axis_xy_m[0], w.steer_axis_xy_m[1]);
                    outside_footprint_m(&robot.base.footprint, axis)
                        + w.contact_offset_m.abs()
                        + w.radius_m.hypot(WHEEL_WIDTH_M / 2.0)
                })
                .fold(0.0, f64::max),
        })
    }

    /// The operator acts: forces on the hands (routed into the arm plants), or, for the
    /// gamepad at the operator rate, the state of its sticks and enable button.
    pub(crate) fn operator_phase(&mut self) -> Option<GamepadState> {
        let t_s = self.clock.now_s();
        let k = self.clock.steps();
        let pose = self.base.pose();
        let mut gamepad = None;
        match &mut self.operator {
            OperatorState::Guide(guide) => {
                let twist = self.base.body_twist();
                let mut pos = [Vector3::zeros(); 2];
                let mut vel = [Vector3::zeros(); 2];
                for (i, arm) in self.arms.iter().enumerate() {
                    let hand = arm.plant.hand_in_base_m();
                    pos[i] = gripper_in_world(&pose, &hand);
                    // Rigid motion of the hand point with the base plus the arm's own motion.
                    let v_b = Vector3::new(
                        twist.x_mps - twist.yaw_radps * hand.y,
                        twist.y_mps + twist.yaw_radps * hand.x,
                        0.0,
                    ) + arm.plant.hand_velocity_base_mps();
                    vel[i] = rotate_to_world(&pose, &v_b);
                }
                let c = self.last_robot_clearance;
                guide.see_wall(c.robot_point, c.wall_point, c.distance_m);
                self.force_world = guide.step(t_s, self.dt_s, &pose, pos, vel);
            }
            OperatorState::Scripted {
                forces,
                grip,
                moves,
                ..
            } => {
                self.force_world = forces.forces_at(t_s, &pose);
                if let Some((grip, taken_b_m)) = grip {
                    for (i, arm) in self.arms.iter().enumerate() {
                        let side = [ArmSide::Left, ArmSide::Right][i];
                        let moved = HandMove::hold_at(moves, side, t_s);
                        if self.force_world[i].is_none() && moved.is_none() {
                            taken_b_m[i] = None;
                            continue;
                        }
                        // Held where the hand took it, plus where its moves have taken it;
                        // {B} and the world share the vertical.
                        let hand_b = arm.plant.hand_in_base_m();
                        let held_b = *taken_b_m[i].get_or_insert(hand_b)
                            + moved.unwrap_or_else(Vector3::zeros);
                        let v_b = arm.plant.hand_velocity_base_mps();
                        let hold_b = grip.force_base_n(&hand_b, &held_b, &v_b);
                        let f = self.force_world[i].get_or_insert_with(Vector3::zeros);
                        *f += rotate_to_world(&pose, &hold_b);
                    }
                }
            }
            OperatorState::Sticks { segments, .. } => {
                self.force_world = [None; 2];
                if k.is_multiple_of(self.operator_div) {
                    gamepad = Some(StickSegment::state_at(segments, t_s));
                }
            }
            OperatorState::Gamepad(op) => {
                self.force_world = [None; 2];
                if k.is_multiple_of(self.operator_div) {
                    let dt = self.dt_s * self.operator_div as f64;
                    gamepad = Some(op.step(t_s, dt, &pose));
                }
            }
        }
        for i in 0..2 {
            self.force_base[i] = self.force_world[i].map(|f| self.base.base_from_world_vector(f));
            let plant = &mut self.arms[i].plant;
            match self.force_base[i] {
                Some(f) => plant.set_external_forces(&[ExternalForce::AtHand { force_base_n: f }]),
                None => plant.set_external_forces(&[]),
            }
        }
        gamepad
    }

    pub(crate) fn plant_phase(&mut self) {
        for arm in &mut self.arms {
            arm.plant.step(self.dt_s);
        }
        self.base.step(self.dt_s);
        self.wheels = self.base.wheels();
    }

    pub(crate) fn operator_progress(&self) -> f64 {
        match &self.operator {
            OperatorState::Guide(g) => g.progress(),
            OperatorState::Gamepad(op) => op.progress(),
            OperatorState::Scripted { end_s, .. } | OperatorState::Sticks { end_s, .. } => {
                if *end_s > 0.0 {
                    (self.clock.now_s() / end_s).min(1.0)
                } else {
                    1.0
                }
            }
        }
    }

    fn operator_finished(&self) -> bool {
        match &self.operator {
            OperatorState::Guide(g) => g.finished(),
            OperatorState::Gamepad(op) => op.finished(),
            OperatorState::Scripted { end_s, .. } | OperatorState::Sticks { end_s, .. } => {
                self.clock.now_s() >= *end_s
            }
        }
    }

    pub(crate) fn update_metrics(&mut self) {
        let pose = self.base.pose();
        self.circles.clear();
        for arm in &self.arms {
            let poses = arm.plant.poses();
            let elbow = poses.joint_origin_m(arm.elbow);
            let hand = poses.hand_position_m();
            let mid = (elbow + hand) * 0.5;
            for (p, r) in [
                (elbow, FOREARM_RADIUS_M),
                (mid, FOREARM_RADIUS_M),
                (hand, GRIPPER_RADIUS_M),
            ] {
                self.circles.push(BodyCircle {
                    x_m: p.x,
                    y_m: p.y,
                    radius_m: r,
                });
            }
        }
        // The chassis: its footprint and, when a wall is near enough to matter, each wheel's
        // outline at its steering angle (a steered wheel reaches past the footprint).
        let fc = chassis_clearance(
            &self.world,
            &self.footprint,
            &pose,
            &self.wheels,
            &self.wheel_size_m,
            self.wheel_reach_m,
        );
        // The arms' discs, nearer than the chassis or not (a tie is the chassis's).
        let rc = self
            .world
            .body_circles_clearance_nearer(&pose, &self.circles, fc);
        let m = &mut self.metrics;
        m.min_clearance_m = m.min_clearance_m.min(fc.distance_m);
        m.min_clearance_with_arms_m = m.min_clearance_with_arms_m.min(rc.distance_m);
        let hit = rc.is_collision();
        if hit && !m.in_collision {
            m.collisions += 1;
        }
        if hit {
            m.collision_steps += 1;
        }
        m.in_collision = hit;
        let fhit = fc.is_collision();
        if fhit && !m.footprint_in_collision {
            m.footprint_collisions += 1;
        }
        m.footprint_in_collision = fhit;
        // Forces at one gripper: the larger of the two now (0 when nobody holds an arm);
        // the peak and the mean are of that same quantity, so mean <= peak.
        let applied_n = self
            .force_world
            .iter()
            .flatten()
            .map(|f| f.norm())
            .fold(0.0, f64::max);
        m.peak_force_n = m.peak_force_n.max(applied_n);
        m.force_sum_n += applied_n;
        for (i, f) in self.force_world.iter().enumerate() {
            let n = f.map_or(0.0, |f| f.norm());
            m.peak_gripper_force_n[i] = m.peak_gripper_force_n[i].max(n);
            m.gripper_force_sum_n[i] += n;
        }
        for n in m.estimated_force_n.into_iter().flatten() {
            m.peak_estimated_force_n = m.peak_estimated_force_n.max(n);
        }
        if m.reorienting {
            m.reorienting_steps += 1;
        }
        let twist = self.base.body_twist();
        m.peak_speed_mps = m.peak_speed_mps.max(twist.linear_speed_mps());
        if twist.linear_speed_mps() < ON_SPOT_SPEED_MPS {
            m.on_spot_turn_rad += twist.yaw_radps.abs() * self.dt_s;
        }
        m.twist_samples.observe(
            self.clock.steps(),
            twist.x_mps,
            twist.y_mps,
            twist.yaw_radps,
        );
        self.last_footprint_clearance = fc;
        self.last_robot_clearance = rc;

        // End conditions.
        let centre = pose.position();
        let t_s = self.clock.now_s();
        let visited = self.visits.len();
        if let Some(next) = self.end.after_visiting.get(visited)
            && self.world.region(next).is_some_and(|r| r.contains(centre))
        {
            self.visits.push(Visit {
                region: next.clone(),
                t_s,
            });
        }
        let visits_done = self.visits.len() >= self.end.after_visiting.len();
        let region_ok = match &self.end.in_region {
            Some(r) => visits_done && self.world.region(r).is_some_and(|r| r.contains(centre)),
            None => true,
        };
        let operator_ok = !self.end.operator_finished || self.operator_finished();
        let done = !self.end.is_time_only() && visits_done && region_ok && operator_ok;
        if done {
            if let Some(r) = &self.end.in_region
                && !self.visits.iter().any(|v| &v.region == r)
            {
                self.visits.push(Visit {
                    region: r.clone(),
                    t_s,
                });
            }
            self.finished = Some(EndReason::Completed);
        } else if self.clock.now_ns() >= self.duration_ns {
            self.finished = Some(if self.end.is_time_only() {
                EndReason::Completed
            } else {
                EndReason::Timeout
            });
        }
    }

    /// The metrics so far.
    pub(crate) fn summary(&self) -> RunSummary {
        let m = &self.metrics;
        let duration_s = self.clock.now_s();
        let path_length_m = self.base.path_length_m();
        let steps = self.clock.steps();
        let (jerk_rms_mps3, yaw_jerk_rms_radps3) = m.twist_samples.metrics(self.dt_s);
        RunSummary {
            scenario: self.name.clone(),
            seed: self.seed,
            operator: self.operator_kind.to_string(),
            completed: self.finished == Some(EndReason::Completed),
            end_reason: self.finished.unwrap_or(EndReason::Timeout),
            duration_s,
            sim_steps: steps,
            reorientation_stops: m.reorientation_stops,
            reorientation_time_s: m.reorienting_steps as f64 * self.dt_s,
            collisions: m.collisions,
            footprint_collisions: m.footprint_collisions,
            time_in_collision_s: m.collision_steps as f64 * self.dt_s,
            min_clearance_m: m.min_clearance_m,
            min_clearance_with_arms_m: m.min_clearance_with_arms_m,
            peak_force_n: m.peak_force_n,
            peak_estimated_force_n: m.peak_estimated_force_n,
            mean_force_n: if steps > 0 {
                m.force_sum_n / steps as f64
            } else {
                0.0
            },
            peak_gripper_force_n: m.peak_gripper_force_n,
            on_spot_turn_rad: m.on_spot_turn_rad,
            mean_gripper_force_n: m
                .gripper_force_sum_n
                .map(|sum| if steps > 0 { sum / steps as f64 } else { 0.0 }),
            path_length_m,
            mean_speed_mps: if duration_s > 0.0 {
                path_length_m / duration_s
            } else {
                0.0
            },
            peak_speed_mps: m.peak_speed_mps,
            final_pose: self.base.pose().into(),
            estimator_invalid_count: m.estimator_invalid_count,
            commands_lost: m.commands_lost,
            slip_rms_mps: self.base.slip_rms_mps(),
            jerk_rms_mps3,
            yaw_jerk_rms_radps3,
            visits: self.visits.clone(),
            operator_progress: self.operator_progress(),
        }
    }
}

/// A device's controller is bus-off in a window (`device_bus_off`).
#[derive(Debug, Clone, Copy)]
struct BusOffWindow {
    node: CanNodeId,
    at_s: f64,
    until_s: Option<f64>,
    applied: bool,
}

/// A device falls silent in a window (`device_silent`).
#[derive(Debug, Clone, Copy)]
struct SilentWindow {
    node: CanNodeId,
    at_s: f64,
    until_s: Option<f64>,
    applied: bool,
}

/// A scheduled device fault that began or ended in a [`SimHardware::step`] (taken with
/// [`SimHardware::take_fault_changes`]): when a networked test or an operator needs to know
/// when, in simulated and wall time, a scenario fault actually hit the bus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultChange {
    /// `"device_silent"` or `"device_bus_off"` (the scenario's names).
    pub kind: &'static str,
    /// The faulted module's CAN node id.
    pub can_node: u8,
    /// Whether the fault began (`true`) or ended.
    pub on: bool,
    /// Simulated time of the step that applied it, ns.
    pub sim_ns: u64,
}

/// The simulated robot hardware: [`Physics`] driven by the CAN device emulators, with the
/// hosts (the real nodes, over a tunnel) attached to the bus. See the module docs.
pub struct SimHardware {
    phys: Physics,
    bus: CanBus,
    devices: DeviceSet,
    hosts: Vec<(String, BusNode)>,
    received: Vec<Vec<StampedFrame>>,
    silent: Vec<SilentWindow>,
    bus_off: Vec<BusOffWindow>,
    sensor_fault: [Vec<(f64, f64)>; 2],
    command_loss: Vec<(f64, f64)>,
    joint_noise_std_rad: f64,
    noise: ChaCha8Rng,
    gamepad_device: SimulatedF710,
    gamepad: Option<Vec<InputEvent>>,
    joint_scratch: Vec<JointSensors>,
    tau_scratch: Vec<f64>,
    tx_refused: u64,
    /// Fault windows that began or ended, not yet taken (at most two per window).
    fault_changes: Vec<FaultChange>,
}

/// A standard normal draw (Box-Muller), so that only `rand` is needed.
fn normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = rng.random::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn in_window(windows: &[(f64, f64)], t_s: f64) -> bool {
    windows.iter().any(|&(a, b)| t_s >= a && t_s < b)
}

impl SimHardware {
    /// The hardware of `scenario`, with one host controller on the bus per name in `hosts`
    /// (e.g. `["torso", "base"]`). Every scenario fault is taken: the hardware ones act here,
    /// `command_loss` is reported by [`SimHardware::command_loss`] for the transport.
    pub fn new(scenario: &Scenario, hosts: &[&str]) -> Result<SimHardware, RunError> {
        let mut drop = 0.0f64;
        let mut silent = Vec::new();
        let mut bus_off = Vec::new();
        let mut sensor_fault = [Vec::new(), Vec::new()];
        let mut command_loss = Vec::new();
        let mut joint_noise_std_rad = 0.0f64;
        for (i, f) in scenario.file.faults.iter().enumerate() {
            match *f {
                Fault::CanDrop { fraction } => drop = 1.0 - (1.0 - drop) * (1.0 - fraction),
                Fault::DeviceSilent {
                    can_node,
                    at_s,
                    until_s,
                } => silent.push(SilentWindow {
                    node: CanNodeId::new(can_node)
                        .map_err(|e| setup(format!("faults[{i}]"))(e.to_string()))?,
                    at_s,
                    until_s,
                    applied: false,
                }),
                Fault::DeviceBusOff {
                    can_node,
                    at_s,
                    until_s,
                } => bus_off.push(BusOffWindow {
                    node: CanNodeId::new(can_node)
                        .map_err(|e| setup(format!("faults[{i}]"))(e.to_string()))?,
                    at_s,
                    until_s,
                    applied: false,
                }),
                Fault::CommandLoss { start_s, end_s } => command_loss.push((start_s, end_s)),
                Fault::JointNoise { std_rad } => {
                    joint_noise_std_rad = joint_noise_std_rad.hypot(std_rad)
                }
                Fault::ArmSensorFault {
                    arm,
                    start_s,
                    end_s,
                } => sensor_fault[arm as usize].push((start_s, end_s)),
            }
        }
        let phys = Physics::new(scenario)?;
        let mut bus = CanBus::new(BusConfig {
            seed: scenario.seed ^ 0xbb67_ae85_84ca_a73b,
            faults: FaultConfig {
                drop_probability: drop,
                error_probability: 0.0,
            },
            ..BusConfig::default()
        })
        .map_err(|e| setup("CAN bus")(e.to_string()))?;
        let devices = DeviceSet::new(&scenario.robot, &mut bus, DeviceSetConfig::default())
            .map_err(|e| setup("CAN devices")(e.to_string()))?;
        let mut host_nodes = Vec::new();
        for h in hosts {
            let node = bus
                .attach(format!("host_{h}"))
                .map_err(|e| setup("CAN bus")(e.to_string()))?;
            host_nodes.push(((*h).to_owned(), node));
        }
        let mut hw = SimHardware {
            received: vec![Vec::new(); host_nodes.len()],
            hosts: host_nodes,
            phys,
            bus,
            devices,
            silent,
            bus_off,
            sensor_fault,
            command_loss,
            joint_noise_std_rad,
            noise: ChaCha8Rng::seed_from_u64(scenario.seed ^ 0x6a09_e667_f3bc_c908),
            gamepad_device: SimulatedF710::default(),
            gamepad: None,
            joint_scratch: Vec::new(),
            tau_scratch: Vec::new(),
            tx_refused: 0,
            fault_changes: Vec::new(),
        };
        hw.feed_sensors();
        hw.phys.update_metrics();
        Ok(hw)
    }

    /// The device fault windows that began or ended since the last call, in order. Kept
    /// until taken; at most two per scheduled window, so a caller that never takes them
    /// holds a few bytes per fault.
    pub fn take_fault_changes(&mut self) -> std::vec::Drain<'_, FaultChange> {
        self.fault_changes.drain(..)
    }

    /// The host names, in the order of [`SimHardware::new`].
    pub fn hosts(&self) -> impl Iterator<Item = &str> {
        self.hosts.iter().map(|(n, _)| n.as_str())
    }

    /// Index of host `name`.
    pub fn host_index(&self, name: &str) -> Option<usize> {
        self.hosts.iter().position(|(n, _)| n == name)
    }

    /// Queues frames from host `host` (index) on the bus at `at_ns` (not before the bus's
    /// current time). Frames the bus refuses (queue full, bus-off) are counted and dropped.
    pub fn transmit(&mut self, host: usize, frames: &[CanFrame], at_ns: u64) {
        let Some(&(_, node)) = self.hosts.get(host) else {
            return;
        };
        for f in frames {
            if self.bus.transmit(node, *f, at_ns).is_err() {
                self.tx_refused += 1;
            }
        }
    }

    /// Frames that reached host `host` since the last call, in bus order.
    pub fn take_received(&mut self, host: usize) -> Vec<StampedFrame> {
        self.received
            .get_mut(host)
            .map(std::mem::take)
            .unwrap_or_default()
    }

    /// The simulated gamepad's input events since the last call (once per operator period
    /// while the operator is the gamepad, an empty list when nothing changed), for
    /// `<ns>/sim/gamepad`.
    pub fn take_gamepad_events(&mut self) -> Option<Vec<InputEvent>> {
        self.gamepad.take()
    }

    /// Whether a `command_loss` fault is on now: the network between the nodes loses the
    /// velocity commands sent at this instant (the in-process transport drops them and
    /// counts them with [`SimHardware::count_command_lost`]).
    pub fn command_loss(&self) -> bool {
        in_window(&self.command_loss, self.phys.clock.now_s())
    }

    /// Counts one velocity command lost to `command_loss` (for the summary).
    pub fn count_command_lost(&mut self) {
        self.phys.metrics.commands_lost += 1;
    }

    /// A wrench the guide published (`<ns>/torso/arm/<side>/wrench`): a valid one's force
    /// magnitude is held for `peak_estimated_force_n` until the next; an invalid one is
    /// counted in `estimator_invalid_count` and clears the arm's estimate.
    pub fn observe_wrench(&mut self, w: &ArmWrench) {
        let i = w.side as usize;
        let [x, y, z] = w.force_base_n;
        let n = (x * x + y * y + z * z).sqrt();
        let m = &mut self.phys.metrics;
        if w.valid && n.is_finite() {
            m.estimated_force_n[i] = Some(n);
        } else {
            m.estimated_force_n[i] = None;
            m.estimator_invalid_count += 1;
        }
    }

    /// The base's state (`<ns>/base/state`): its reorientation count and mode, held until
    /// the next.
    pub fn observe_base_state(&mut self, s: &BaseState) {
        let m = &mut self.phys.metrics;
        m.reorientation_stops = u64::from(s.reorientation_count);
        m.reorienting = s.mode == SteeringMode::Reorienting;
    }

    /// One physics step (nothing once the run has ended). Returns whether the run goes on.
    pub fn step(&mut self) -> bool {
        if self.phys.finished.is_some() {
            return false;
        }
        let now = self.phys.clock.now_ns();
        let t_s = self.phys.clock.now_s();
        for w in &mut self.silent {
            let on = t_s >= w.at_s && w.until_s.is_none_or(|u| t_s < u);
            if on != w.applied {
                w.applied = on;
                let _ = self.devices.set_silent(&mut self.bus, w.node, on);
                self.fault_changes.push(FaultChange {
                    kind: "device_silent",
                    can_node: w.node.get(),
                    on,
                    sim_ns: now,
                });
            }
        }
        for w in &mut self.bus_off {
            let on = t_s >= w.at_s && w.until_s.is_none_or(|u| t_s < u);
            if on != w.applied {
                w.applied = on;
                let _ = if on {
                    self.devices.force_bus_off(&mut self.bus, w.node)
                } else {
                    self.devices.reset_bus_node(&mut self.bus, w.node)
                };
                self.fault_changes.push(FaultChange {
                    kind: "device_bus_off",
                    can_node: w.node.get(),
                    on,
                    sim_ns: now,
                });
            }
        }
        if let Some(state) = self.phys.operator_phase() {
            self.gamepad = Some(self.gamepad_device.events(&state));
        }
        self.devices.step(&mut self.bus, now);
        for (i, (_, node)) in self.hosts.iter().enumerate() {
            while let Some(f) = self.bus.recv(*node) {
                self.received[i].push(f);
            }
        }
        for side in ArmSide::BOTH {
            let arm = &mut self.phys.arms[side as usize];
            self.tau_scratch.clear();
            self.tau_scratch.extend(
                self.devices
                    .arm(side)
                    .map(|j| j.actuator_command().torque_nm),
            );
            self.tau_scratch.resize(arm.dof, 0.0);
            if arm.plant.set_torque_command_nm(&self.tau_scratch).is_err() {
                self.tau_scratch.fill(0.0);
                let _ = arm.plant.set_torque_command_nm(&self.tau_scratch);
            }
        }
        let mut cmds = [WheelCommand {
            steer_rad: 0.0,
            drive_mps: 0.0,
        }; 4];
        for (c, w) in cmds.iter_mut().zip(self.devices.wheels()) {
            let sp = w.setpoint();
            *c = WheelCommand {
                steer_rad: sp.steer_rad,
                drive_mps: sp.drive_mps,
            };
        }
        self.phys.base.set_wheel_commands(&cmds);
        self.phys.plant_phase();
        self.feed_sensors();
        self.phys.clock.advance();
        self.phys.update_metrics();
        self.phys.finished.is_none()
    }

    fn feed_sensors(&mut self) {
        let t_s = self.phys.clock.now_s();
        for side in ArmSide::BOTH {
            let faulted = in_window(&self.sensor_fault[side as usize], t_s);
            let plant = &self.phys.arms[side as usize].plant;
            self.joint_scratch.clear();
            for j in 0..plant.q_rad().len() {
                let noise = if self.joint_noise_std_rad > 0.0 {
                    self.joint_noise_std_rad * normal(&mut self.noise)
                } else {
                    0.0
                };
                self.joint_scratch.push(JointSensors {
                    // A failed encoder reads nothing usable: the module faults
                    // (`EncoderError`, zero torque) and stays faulted.
                    position_rad: if faulted {
                        f64::NAN
                    } else {
                        plant.q_rad()[j] + noise
                    },
                    velocity_radps: plant.qd_radps()[j],
                    torque_nm: plant.actuator_torque_nm()[j],
                });
            }
            let _ = self.devices.update_arm_sensors(side, &self.joint_scratch);
        }
        let wheels: Vec<WheelSensors> = self
            .phys
            .wheels
            .iter()
            .map(|w| WheelSensors {
                steer_rad: w.steer_rad,
                drive_mps: w.drive_mps,
                steer_torque_nm: 0.0,
            })
            .collect();
        let _ = self.devices.update_wheel_sensors(&wheels);
    }

    /// The metrics so far.
    pub fn summary(&self) -> RunSummary {
        self.phys.summary()
    }

    /// The metrics so far, marked as interrupted (the run was stopped from outside).
    pub fn interrupted_summary(&self) -> RunSummary {
        let mut s = self.phys.summary();
        s.completed = false;
        s.end_reason = EndReason::Interrupted;
        s
    }

    /// The scenario's simulated duration limit, ns.
    pub fn duration_ns(&self) -> u64 {
        self.phys.duration_ns
    }

    /// The arm plants' joint angles `[left, right]`.
    pub fn arm_q_rad(&self) -> [&[f64]; 2] {
        [
            self.phys.arms[0].plant.q_rad(),
            self.phys.arms[1].plant.q_rad(),
        ]
    }

    /// Each gripper in the world `[left, right]`.
    pub fn gripper_world_m(&self) -> [Vector3<f64>; 2] {
        let pose = self.phys.base.pose();
        [0, 1].map(|i| gripper_in_world(&pose, &self.phys.arms[i].plant.hand_in_base_m()))
    }

    /// Force the operator applies at each gripper now, world frame (`[left, right]`).
    pub fn force_world_n(&self) -> [Option<Vector3<f64>>; 2] {
        self.phys.force_world
    }

    /// The clearance counting the arms, after the last step.
    pub fn robot_clearance(&self) -> Clearance {
        self.phys.last_robot_clearance
    }

    /// The wheel states of the base plant.
    pub fn wheels(&self) -> &[WheelActual; 4] {
        &self.phys.wheels
    }

    /// Simulated time now, ns.
    pub fn now_ns(&self) -> u64 {
        self.phys.clock.now_ns()
    }

    /// The simulator's clock.
    pub fn clock(&self) -> &StepClock {
        &self.phys.clock
    }

    /// Physics step period, ns.
    pub fn step_ns(&self) -> u64 {
        self.phys.clock.step_ns()
    }

    /// The rates of the scenario.
    pub fn rates(&self) -> Rates {
        self.phys.rates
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

    /// Force the operator applies at each gripper now, in `{B}` (`[left, right]`).
    pub fn force_base_n(&self) -> [Option<Vector3<f64>>; 2] {
        self.phys.force_base
    }

    /// The chassis clearance after the last step.
    pub fn footprint_clearance(&self) -> Clearance {
        self.phys.last_footprint_clearance
    }

    /// `Some` once the run has ended.
    pub fn finished(&self) -> Option<EndReason> {
        self.phys.finished
    }

    /// Operator progress (0..1).
    pub fn operator_progress(&self) -> f64 {
        self.phys.operator_progress()
    }

    /// The guide's position in the world, when the operator is a guide.
    pub fn guide_position(&self) -> Option<Point2<f64>> {
        match &self.phys.operator {
            OperatorState::Guide(g) => Some(g.position_m()),
            _ => None,
        }
    }

    /// Bus statistics.
    pub fn bus_stats(&self) -> BusStats {
        self.bus.stats()
    }

    /// Host frames the bus refused (full queue, bus-off).
    pub fn tx_refused(&self) -> u64 {
        self.tx_refused
    }

    /// The device emulators.
    pub fn devices(&self) -> &DeviceSet {
        &self.devices
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::FRAC_PI_4;

    use handguide_protocol::robot::RobotDescription;
    use nalgebra::Vector2;

    use super::*;

    /// IRL-1's front-left wheel steered to `s`, the others straight (contact points from the
    /// description: axis plus the offset along the wheel's left normal `(−sin s, cos s)`).
    fn wheels_with_front_left_at(s: f64) -> [WheelActual; 4] {
        let robot = RobotDescription::irl1();
        std::array::from_fn(|i| {
            let w = &robot.base.wheels[i];
            let steer = if i == 0 { s } else { 0.0 };
            WheelActual {
                steer_rad: steer,
                steer_rate_radps: 0.0,
                drive_mps: 0.0,
                contact_in_base_m: Vector2::new(w.steer_axis_xy_m[0], w.steer_axis_xy_m[1])
                    + w.contact_offset_m * Vector2::new(-steer.sin(), steer.cos()),
            }
        })
    }

    /// A wall along the robot's left side 3 cm beyond the footprint: straight wheels leave
    /// the footprint's 3 cm; a wheel steered 45° reaches past it, its outer corner at
    /// `y = 0.19 + 0.06 cos s + 0.10 sin s + 0.03 cos s` (axis, offset, half the diameter,
    /// half the width), which is 5.6 mm from the wall at 0.33 m; the far wheels are never
    /// checked while the wall is out of reach.
    #[test]
    fn a_steered_wheel_reaching_past_the_footprint_counts_in_the_chassis_clearance() {
        let robot = RobotDescription::irl1();
        let fp = robot.base.footprint;
        let mut world = World::empty("wall");
        world.add_wall("left", Point2::new(-2.0, 0.33), Point2::new(2.0, 0.33));
        let size = std::array::from_fn(|i| [2.0 * robot.base.wheels[i].radius_m, WHEEL_WIDTH_M]);
        let pose = Pose2::ORIGIN;
        let straight = chassis_clearance(
            &world,
            &fp,
            &pose,
            &wheels_with_front_left_at(0.0),
            &size,
            1.0,
        );
        assert!((straight.distance_m - 0.03).abs() < 1e-9, "{straight:?}");
        let s = FRAC_PI_4;
        let corner_y = 0.19 + 0.06 * s.cos() + 0.10 * s.sin() + 0.03 * s.cos();
        let steered = chassis_clearance(
            &world,
            &fp,
            &pose,
            &wheels_with_front_left_at(s),
            &size,
            1.0,
        );
        assert!(
            (steered.distance_m - (0.33 - corner_y)).abs() < 1e-9,
            "{steered:?} against {}",
            0.33 - corner_y
        );
        // Moved 1 cm closer the steered wheel touches the wall, the footprint does not.
        let closer = Pose2::new(0.0, 0.01, 0.0);
        let hit = chassis_clearance(
            &world,
            &fp,
            &closer,
            &wheels_with_front_left_at(s),
            &size,
            1.0,
        );
        assert!(hit.is_collision() && !world.footprint_collides(&fp, &closer));
        // Out of reach: the footprint's clearance alone.
        let skipped = chassis_clearance(
            &world,
            &fp,
            &pose,
            &wheels_with_front_left_at(s),
            &size,
            0.01,
        );
        assert!((skipped.distance_m - 0.03).abs() < 1e-9);
    }
}

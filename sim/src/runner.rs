//! The in-process runner: the simulated hardware ([`SimHardware`]) and the node cores we
//! deploy (`handguide_cores`: [`ArmLoop`], [`TeleopLoop`], [`GuideLoop`], [`BaseLoop`]) in
//! one loop. The cores exchange the same CBOR messages and CAN frames they exchange over
//! Zenoh, at the same ticks and in the same order as the Zenoh lockstep of `handguide sim`
//! (`docs/NODES.md`, "Lockstep simulation"), with no Zenoh in between: this is the one
//! composition of the controllers, driven in process. The two give the same
//! [`RunSummary`], field for field (`tests/one_stack.rs`).
//!
//! # One tick `t` (one physics step, 1 ms by default)
//!
//! 1. **The simulator publishes**: the CAN frames that reached each host controller by `t`
//!    go to that host's node (torso → arm, base → base), in bus order; the simulated
//!    gamepad's input events (when they changed) go to the teleop node as a `SimGamepad`.
//! 2. **The nodes step** in the lockstep order arm, teleop, guide, base, each at the ticks
//!    its period divides (arm 1 ms, teleop 20 ms, guide and base 10 ms). A node first
//!    handles every message delivered to it since its last step, its clock still reading
//!    that step's time (as its shell handles a message on arrival between two ticks), then
//!    its clock moves to `t` and it steps with the CAN events read since its last step.
//!    What it publishes is sealed (stamped, sequenced, encoded) by its outbox and delivered
//!    at once: to the nodes after it in the order this tick, to the ones before it at their
//!    next step.
//! 3. **The simulator takes in** the frames the hosts sent (torso's, then base's, onto the
//!    bus at `t`), the guide's wrenches and the base's state (for the metrics), and steps
//!    the physics to `t + dt`.
//!
//! Scenario options that configure the controllers ([`Scenario::node_params`]) are set
//! through each core's run-time parameters before the first tick, as the sim node sets them
//! over Zenoh. `command_loss` (a fault of the network) is played here by the transport:
//! velocity commands sent in its window are dropped and counted.
//!
//! The world does not push back: a robot that hits a wall goes through it, and the event is
//! counted as a collision onset ([`RunSummary::collisions`]). Everything random is seeded
//! from the scenario's seed and nothing reads a wall clock, so the same scenario and seed
//! give a bit-identical trace.

use handguide_control::guidance::Twist2;
use handguide_control::steering::SteeringState;
use handguide_cores::arm::{ArmCore, ArmCoreConfig, ArmLoop, ArmTick};
use handguide_cores::base::{BaseCore, BaseCoreConfig, BaseLoop, BaseStepOut};
use handguide_cores::can::CanEvent;
use handguide_cores::guide::{GuideCore, GuideCoreConfig, GuideLoop};
use handguide_cores::inbox::{FreshnessWindow, Outbox};
use handguide_cores::params::Params;
use handguide_cores::teleop::{AxisMap, TeleopCore, TeleopLoop};
use handguide_protocol::can::CanFrame;
use handguide_protocol::codec;
use handguide_protocol::msg::{
    ArmSide, ArmWrench, BaseState, CmdSource, CmdVel, JointState, SimGamepad, SteeringMode,
};
use handguide_protocol::{Header, NodeName};
use nalgebra::Vector3;

use crate::base_plant::{BasePlant, WheelActual};
use crate::clock::StepClock;
use crate::hardware::SimHardware;
use crate::scenario::Scenario;
use crate::world::{Clearance, Pose2, World};

pub use crate::summary::{
    EndReason, FOREARM_RADIUS_M, GRIPPER_RADIUS_M, PoseSummary, RunError, RunSummary, Visit,
};

const MS: u64 = 1_000_000;

/// The lockstep order of the stack's nodes (data flow: joints → gamepad → estimates →
/// commands); the Zenoh lockstep uses the same.
pub const LOCKSTEP_ORDER: [&str; 4] = ["arm", "teleop", "guide", "base"];

/// The host controllers on the simulated bus, in the order the simulator takes in their
/// frames: the torso computer (arm node), the base computer (base node).
pub const HOSTS: [&str; 2] = ["torso", "base"];

/// The node cores' configurations: the nodes' defaults (`ArmNodeConfig::default()` and
/// friends in the `handguide` crate, whose tests check they agree with these), which the
/// simulation configs in `deploy/nodes/*-sim.toml` keep.
#[derive(Debug, Clone, PartialEq)]
pub struct StackConfig {
    /// The arm core (1 kHz, 200 Hz exchange, 20 ms feedback timeout, both arms).
    pub arm: ArmCoreConfig,
    /// Freshness of the arm's e-stop resets.
    pub arm_estop_window: FreshnessWindow,
    /// The guide core (100 Hz, 50 ms staleness, the exact least-squares estimator).
    pub guide: GuideCoreConfig,
    /// How far ahead of the guide's clock a joint state may be stamped.
    pub guide_max_future_ns: u64,
    /// Freshness of the base's commands and e-stop resets.
    pub base_window: FreshnessWindow,
    /// The teleop node's command period (50 Hz).
    pub teleop_period_ns: u64,
    /// Freshness of the simulated gamepad's messages at the teleop node.
    pub teleop_window: FreshnessWindow,
}

impl Default for StackConfig {
    fn default() -> Self {
        let window = FreshnessWindow {
            max_age_ns: 100 * MS,
            max_future_ns: 20 * MS,
        };
        StackConfig {
            arm: ArmCoreConfig::default(),
            arm_estop_window: window,
            guide: GuideCoreConfig::default(),
            guide_max_future_ns: 20 * MS,
            base_window: window,
            teleop_period_ns: 20 * MS,
            teleop_window: handguide_cores::teleop::SIM_GAMEPAD_WINDOW,
        }
    }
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
    /// The last command of the source the base obeys (zero when it obeys none).
    pub twist_cmd: Twist2,
    /// The last command the guide (or, with the gamepad, teleop) published.
    pub twist_requested: Twist2,
    /// Wheel states of the base plant.
    pub wheels: &'a [WheelActual; 4],
    /// The base's steering mode, as its last `BaseState` says.
    pub steering_state: SteeringState,
    /// Reorientation stops so far (the base's count).
    pub reorientation_stops: u64,
    /// Joint angles `[left, right]`.
    pub q_rad: [&'a [f64]; 2],
    /// Gripper positions in the world `[left, right]`.
    pub gripper_world_m: [Vector3<f64>; 2],
    /// Force the operator applies, world frame (`None`: not held).
    pub force_world_n: [Option<Vector3<f64>>; 2],
    /// The same force in `{B}`.
    pub force_base_n: [Option<Vector3<f64>>; 2],
    /// The guide's latest estimate of the hand force in `{B}` (zero when invalid or none).
    pub estimated_force_base_n: [Vector3<f64>; 2],
    /// Chassis clearance.
    pub footprint_clearance: Clearance,
    /// Clearance with the arms.
    pub robot_clearance: Clearance,
    /// Operator progress (0..1).
    pub operator_progress: f64,
}

/// Wall time of [`Runner::step_timed`]'s two halves (for the benchmark).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StepTimes {
    /// The simulated hardware: people, bus and devices, plants, metrics.
    pub hardware_ns: u64,
    /// The node cores and the in-process transport (sealing and checking every message).
    pub nodes_ns: u64,
}

impl StepTimes {
    /// Sum of the parts.
    pub fn total_ns(&self) -> u64 {
        self.hardware_ns + self.nodes_ns
    }
}

/// One node's place in the lockstep: its period and the time its clock reads.
#[derive(Debug, Clone, Copy)]
struct Slot {
    period_ns: u64,
    clock_ns: u64,
}

impl Slot {
    fn due(&self, t_ns: u64) -> bool {
        t_ns.is_multiple_of(self.period_ns)
    }
}

/// What the transport holds for each node between its steps.
#[derive(Debug, Default)]
struct Mailboxes {
    arm_can: Vec<CanEvent>,
    base_can: Vec<CanEvent>,
    teleop_gamepad: Vec<Vec<u8>>,
    guide_joint_states: Vec<(ArmSide, Vec<u8>)>,
    base_cmd: Vec<(CmdSource, Vec<u8>)>,
    torso_tx: Vec<CanFrame>,
    base_tx: Vec<CanFrame>,
}

struct Outboxes {
    joint_state: [Outbox<JointState>; 2],
    wrench: [Outbox<ArmWrench>; 2],
    guide_cmd: Outbox<CmdVel>,
    teleop_cmd: Outbox<CmdVel>,
    base_state: Outbox<BaseState>,
    gamepad: Outbox<SimGamepad>,
}

/// What the observers see of the nodes' messages.
#[derive(Debug, Default)]
struct Seen {
    guide_cmd: Option<Twist2>,
    teleop_cmd: Option<Twist2>,
    state: Option<BaseState>,
    estimate: [Option<Vector3<f64>>; 2],
}

fn name(s: &str) -> Result<NodeName, RunError> {
    NodeName::new(s).map_err(|e| RunError::Setup {
        what: format!("node name {s}"),
        message: e.to_string(),
    })
}

fn setup(what: &str) -> impl Fn(String) -> RunError + '_ {
    move |message| RunError::Setup {
        what: what.to_owned(),
        message,
    }
}

fn twist_of(c: &CmdVel) -> Twist2 {
    Twist2::new(c.x_mps, c.y_mps, c.yaw_radps)
}

fn steering_state(m: SteeringMode) -> SteeringState {
    match m {
        SteeringMode::Driving => SteeringState::Driving,
        SteeringMode::Decelerating => SteeringState::Decelerating,
        SteeringMode::Reorienting => SteeringState::Reorienting,
        SteeringMode::Stopped => SteeringState::Stopped,
        SteeringMode::EStopped => SteeringState::EStopped,
    }
}

/// Runs one scenario through the node cores. Build with [`Runner::new`], then
/// [`Runner::run`] (or [`Runner::run_with`] to watch every step, or [`Runner::step`] by
/// hand).
pub struct Runner {
    hw: SimHardware,
    arm: ArmLoop,
    teleop: TeleopLoop,
    guide: GuideLoop,
    base: BaseLoop,
    /// The arm's and the base's outputs, kept between steps (their buffers reused).
    arm_out: ArmTick,
    base_out: BaseStepOut,
    /// `[arm, teleop, guide, base]`, as [`LOCKSTEP_ORDER`].
    slots: [Slot; 4],
    mail: Mailboxes,
    out: Outboxes,
    seen: Seen,
}

impl Runner {
    /// The hardware of `scenario` and the node cores with the nodes' default configuration,
    /// the scenario's controller options set as run-time parameters.
    pub fn new(scenario: &Scenario) -> Result<Runner, RunError> {
        Self::with_config(scenario, &StackConfig::default())
    }

    /// [`Runner::new`] with other core configurations.
    pub fn with_config(scenario: &Scenario, config: &StackConfig) -> Result<Runner, RunError> {
        let robot = &scenario.robot;
        let hw = SimHardware::new(scenario, &HOSTS)?;
        let arm = ArmCore::new(robot, config.arm.clone()).map_err(setup("arm core"))?;
        let guide = GuideCore::new(robot, config.guide).map_err(setup("guide core"))?;
        let base_config =
            BaseCoreConfig::for_robot(robot).map_err(|e| setup("base core")(e.to_string()))?;
        let base = BaseCore::new(robot, base_config.clone())
            .map_err(|e| setup("base core")(e.to_string()))?;
        let teleop = TeleopCore::new(AxisMap::default(), robot.limits, None);
        let base = BaseLoop::new(base, config.base_window);
        let mut runner = Runner {
            hw,
            arm: ArmLoop::new(arm, config.arm_estop_window),
            teleop: TeleopLoop::new(teleop, config.teleop_window),
            guide: GuideLoop::new(guide, config.guide_max_future_ns),
            arm_out: ArmTick::default(),
            base_out: BaseStepOut {
                frames: Vec::new(),
                state: base.core().state(),
            },
            base,
            slots: [
                config.arm.period_ns,
                config.teleop_period_ns,
                config.guide.period_ns,
                base_config.period_ns,
            ]
            .map(|period_ns| Slot {
                period_ns: period_ns.max(1),
                clock_ns: 0,
            }),
            mail: Mailboxes::default(),
            out: Outboxes {
                joint_state: [Outbox::new(name("arm")?), Outbox::new(name("arm")?)],
                wrench: [Outbox::new(name("guide")?), Outbox::new(name("guide")?)],
                guide_cmd: Outbox::new(name("guide")?),
                teleop_cmd: Outbox::new(name("teleop")?),
                base_state: Outbox::new(name("base")?),
                gamepad: Outbox::new(name("sim")?),
            },
            seen: Seen::default(),
        };
        for p in scenario.node_params() {
            let target: &mut dyn Params = match p.node {
                "guide" => runner.guide.core_mut(),
                "base" => runner.base.core_mut(),
                "arm" => runner.arm.core_mut(),
                _ => runner.teleop.core_mut(),
            };
            target
                .set_param(p.name, &p.value)
                .map_err(|e| RunError::Setup {
                    what: format!("{} parameter `{}`", p.node, p.name),
                    message: e.to_string(),
                })?;
        }
        Ok(runner)
    }

    /// Simulated time now.
    pub fn now_ns(&self) -> u64 {
        self.hw.now_ns()
    }

    /// The simulator's clock.
    pub fn clock(&self) -> &StepClock {
        self.hw.clock()
    }

    /// The world.
    pub fn world(&self) -> &World {
        self.hw.world()
    }

    /// The base plant.
    pub fn base(&self) -> &BasePlant {
        self.hw.base()
    }

    /// The arm plant of `side`.
    pub fn arm(&self, side: ArmSide) -> &crate::arm_plant::ArmPlant {
        self.hw.arm(side)
    }

    /// The simulated hardware.
    pub fn hardware(&self) -> &SimHardware {
        &self.hw
    }

    /// The base node's core (its counters, parameters, state).
    pub fn base_core(&self) -> &BaseCore {
        self.base.core()
    }

    /// The guide node's core.
    pub fn guide_core(&self) -> &GuideCore {
        self.guide.core()
    }

    /// `Some` once the run has ended.
    pub fn finished(&self) -> Option<EndReason> {
        self.hw.finished()
    }

    /// Physics step period, s.
    pub fn dt_s(&self) -> f64 {
        self.hw.step_ns() as f64 * 1e-9
    }

    /// Plays the whole scenario and returns its metrics.
    pub fn run(&mut self) -> RunSummary {
        while self.step() {}
        self.summary()
    }

    /// Plays the whole scenario, calling `observer` after every physics step.
    pub fn run_with(&mut self, observer: &mut dyn FnMut(&Snapshot)) -> RunSummary {
        while self.step() {
            observer(&self.snapshot());
        }
        self.summary()
    }

    /// One tick (nothing once the run has ended). Returns whether the run goes on.
    pub fn step(&mut self) -> bool {
        if self.hw.finished().is_some() {
            return false;
        }
        self.publish_from_sim();
        self.step_nodes();
        self.take_in_and_step_physics()
    }

    /// [`Runner::step`] with the wall time of its halves (for the benchmark).
    pub fn step_timed(&mut self, times: &mut StepTimes) -> bool {
        if self.hw.finished().is_some() {
            return false;
        }
        let ns = |d: std::time::Duration| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        let t0 = std::time::Instant::now();
        self.publish_from_sim();
        self.step_nodes();
        let t1 = std::time::Instant::now();
        let more = self.take_in_and_step_physics();
        times.nodes_ns += ns(t1 - t0);
        times.hardware_ns += ns(t1.elapsed());
        more
    }

    /// 1. What the devices sent by now, then the gamepad.
    fn publish_from_sim(&mut self) {
        let t = self.hw.now_ns();
        for (host, mailbox) in [(0, &mut self.mail.arm_can), (1, &mut self.mail.base_can)] {
            mailbox.extend(
                self.hw
                    .take_received(host)
                    .into_iter()
                    .map(|f| CanEvent::Frame(f.frame)),
            );
        }
        if let Some(events) = self.hw.take_gamepad_events()
            && !events.is_empty()
        {
            let msg = SimGamepad {
                header: Header::new(
                    NodeName::new("sim").unwrap_or_else(|_| unreachable!()),
                    0,
                    t,
                ),
                events,
            };
            if let Ok(bytes) = self.out.gamepad.seal(msg, t) {
                self.mail.teleop_gamepad.push(bytes);
            }
        }
    }

    /// 2. The nodes in lockstep order.
    fn step_nodes(&mut self) {
        let t = self.hw.now_ns();
        // arm
        if self.slots[0].due(t) {
            self.slots[0].clock_ns = t;
            self.arm
                .step_into(self.mail.arm_can.drain(..), t, &mut self.arm_out);
            self.mail.torso_tx.extend_from_slice(&self.arm_out.frames);
            for js in &self.arm_out.joint_states {
                let i = js.side as usize;
                let side = js.side;
                if let Ok(bytes) = self.out.joint_state[i].seal(js.clone(), t) {
                    self.mail.guide_joint_states.push((side, bytes));
                }
            }
        }
        // teleop
        if self.slots[1].due(t) {
            let now = self.slots[1].clock_ns;
            for bytes in std::mem::take(&mut self.mail.teleop_gamepad) {
                self.teleop.on_sim_gamepad(&bytes, now);
            }
            self.slots[1].clock_ns = t;
            if let Some(cmd) = self.teleop.step(t) {
                self.seen.teleop_cmd = Some(twist_of(&cmd));
                self.send_cmd(CmdSource::Teleop, cmd, t);
            }
        }
        // guide
        if self.slots[2].due(t) {
            let now = self.slots[2].clock_ns;
            for (side, bytes) in std::mem::take(&mut self.mail.guide_joint_states) {
                self.guide.on_joint_state(side, &bytes, now);
            }
            self.slots[2].clock_ns = t;
            let out = self.guide.step(t);
            for (i, w) in out.wrenches.into_iter().enumerate() {
                let Some(w) = w else { continue };
                if let Ok(bytes) = self.out.wrench[i].seal(w, t)
                    && let Ok(w) = codec::decode::<ArmWrench>(&bytes)
                {
                    self.seen.estimate[i] = w.valid.then(|| Vector3::from(w.force_base_n));
                    self.hw.observe_wrench(&w);
                }
            }
            if let Some(cmd) = out.cmd {
                self.seen.guide_cmd = Some(twist_of(&cmd));
                self.send_cmd(CmdSource::Guide, cmd, t);
            }
        }
        // base
        if self.slots[3].due(t) {
            let now = self.slots[3].clock_ns;
            for (source, bytes) in std::mem::take(&mut self.mail.base_cmd) {
                self.base.on_cmd(source.as_str(), &bytes, now);
            }
            self.slots[3].clock_ns = t;
            self.base
                .step_into(self.mail.base_can.drain(..), t, &mut self.base_out);
            self.mail.base_tx.extend_from_slice(&self.base_out.frames);
            if let Ok(bytes) = self.out.base_state.seal(self.base_out.state.clone(), t)
                && let Ok(s) = codec::decode::<BaseState>(&bytes)
            {
                self.hw.observe_base_state(&s);
                self.seen.state = Some(s);
            }
        }
    }

    /// A velocity command on its way to the base (lost in a `command_loss` window).
    fn send_cmd(&mut self, source: CmdSource, cmd: CmdVel, t: u64) {
        let outbox = match source {
            CmdSource::Teleop => &mut self.out.teleop_cmd,
            _ => &mut self.out.guide_cmd,
        };
        let Ok(bytes) = outbox.seal(cmd, t) else {
            return;
        };
        if self.hw.command_loss() {
            self.hw.count_command_lost();
        } else {
            self.mail.base_cmd.push((source, bytes));
        }
    }

    /// 3. The hosts' frames onto the bus at now, then the physics.
    fn take_in_and_step_physics(&mut self) -> bool {
        let t = self.hw.now_ns();
        let torso = std::mem::take(&mut self.mail.torso_tx);
        self.hw.transmit(0, &torso, t);
        let base = std::mem::take(&mut self.mail.base_tx);
        self.hw.transmit(1, &base, t);
        self.hw.step()
    }

    /// The state now.
    pub fn snapshot(&self) -> Snapshot<'_> {
        let hw = &self.hw;
        let state = self.seen.state.as_ref();
        let obeyed = state
            .and_then(|s| s.active_source)
            .and_then(|src| match src {
                CmdSource::Teleop => self.seen.teleop_cmd,
                CmdSource::Guide => self.seen.guide_cmd,
                _ => None,
            })
            .unwrap_or(Twist2::ZERO);
        let requested = self
            .seen
            .guide_cmd
            .or(self.seen.teleop_cmd)
            .unwrap_or(Twist2::ZERO);
        let clock = hw.clock();
        Snapshot {
            step: clock.steps(),
            t_ns: hw.now_ns(),
            t_s: hw.now_ns() as f64 * 1e-9,
            pose: hw.base().pose(),
            body_twist: hw.base().body_twist(),
            twist_cmd: obeyed,
            twist_requested: requested,
            wheels: hw.wheels(),
            steering_state: state.map_or(SteeringState::Stopped, |s| steering_state(s.mode)),
            reorientation_stops: state.map_or(0, |s| u64::from(s.reorientation_count)),
            q_rad: hw.arm_q_rad(),
            gripper_world_m: hw.gripper_world_m(),
            force_world_n: hw.force_world_n(),
            force_base_n: hw.force_base_n(),
            estimated_force_base_n: self.seen.estimate.map(|e| e.unwrap_or_else(Vector3::zeros)),
            footprint_clearance: hw.footprint_clearance(),
            robot_clearance: hw.robot_clearance(),
            operator_progress: hw.operator_progress(),
        }
    }

    /// The metrics so far.
    pub fn summary(&self) -> RunSummary {
        self.hw.summary()
    }
}

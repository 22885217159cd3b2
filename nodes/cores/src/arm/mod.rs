//! The arm node's pure core: joint feedback from CAN → joint impedance with gravity
//! compensation → torque setpoints on CAN, and each arm's joint state for the guide node.
//!
//! # Rates
//!
//! [`ArmCore::tick`] runs at the control rate (1 kHz) on the freshest feedback; every
//! `exchange_every`-th tick (5: the protocol schedule's 200 Hz, `can::schedule`) it sends one
//! [`JointCommand`] per joint with the torque computed on that tick. The modules answer on
//! their own 200 Hz schedule. An arm's [`JointState`] is published once per complete new set
//! of feedback (every joint of the arm heard since the last one): at the exchange rate, with
//! the least latency, and never twice from the same measurements. Host heartbeat and the
//! joints' [`JointGains`] go out at 10 Hz, as the schedule counts them. Every other frame (the
//! e-stop's stop and start, the automatic resets below) goes out on an exchange tick too, so
//! each tick can say when the next frame may go out at the earliest
//! ([`ArmTick::quiet_until_ns`]), whatever comes in meanwhile.
//!
//! # Where the loop is closed
//!
//! [`ImpedanceLoop::Modules`] (the default): every joint is sent its spring and damper in
//! [`JointGains`] (on the first tick, with each 10 Hz heartbeat, with every `Start` sent, and
//! on the next exchange after a parameter changes them or a module that was operational
//! drops out of it or is heard again after a silence) and, at the exchange rate, the gravity
//! compensation as its
//! torque; the module closes `k (q_ref − q) − d q̇` at its own rate. [`ImpedanceLoop::Host`]:
//! zero gains (torque actuators) and the whole law as the torque, on the exchanged feedback;
//! held stiffly, an arm can ring at 20 Hz that way (docs/NODES.md, "Where the impedance loop
//! is closed").
//!
//! # When an arm is not controlled
//!
//! Each tick every arm gets one [`ArmHealth`]. Only `Following` and `Enabling` send the
//! impedance torques; every other verdict sends `JointCommand { torque 0, enable: false }` to
//! every joint of that arm (the module's safe state: power stage off, or its passive brake),
//! and no joint state is published for it. `Following` alone publishes joint states: the
//! deflections only measure a force while every joint follows the impedance law.
//!
//! | verdict | when |
//! |---|---|
//! | `EStopped` | the e-stop is latched |
//! | `DeviceSilent` | a joint's heartbeat has been silent for 300 ms |
//! | `Stale` | a joint's latest feedback is older than `feedback_timeout` (or never came) |
//! | `DeviceFault` | a joint reports a fault (status bit or heartbeat) |
//! | `ControlFault` | the impedance law refused the inputs (non-finite), or an encode failed |
//! | `Enabling` | commands are going out, some joint is not yet enabled |
//! | `Following` | every joint is enabled and following |
//!
//! A module that faulted because this host went quiet (`CommandTimeout`, `HostSilent`: a
//! restart, a stall) is reset and started again once its feedback is fresh, at most once per
//! second; any other fault needs a person (the node only reports it).

mod event_loop;
pub use event_loop::ArmLoop;

use crate::supervision::{HostMonitor, MonitorEvent};
use handguide_control::impedance::{ImpedanceController, JointGains as ImpedanceGains};
use handguide_control::kinematics::ArmModel;
use handguide_protocol::can::heartbeat::HEARTBEAT_RATE_HZ;
use handguide_protocol::can::{
    AnyFrame, CanFrame, DeviceFrame, FaultCode, Heartbeat, JointCommand, JointFeedback, JointGains,
    NodeAction, NodeCommand, NodeId, NodeState, TORSO_HOST, decode_any,
};
use handguide_protocol::msg::diag::names;
use handguide_protocol::msg::{ArmSide, EStop, EStopAction, JointState, JointValues, ParamValue};
use handguide_protocol::robot::RobotDescription;
use handguide_protocol::{Header, NodeName};

use crate::inbox::Counters;
use crate::params::{ParamError, Params, as_bool, as_f64, check_range};

const MS: u64 = 1_000_000;
/// Least time between two automatic resets of one module.
const RESET_INTERVAL_NS: u64 = 1_000 * MS;

/// What the core needs besides the robot description.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmCoreConfig {
    /// Control period, ns (1 ms).
    pub period_ns: u64,
    /// Ticks per CAN exchange (5: 200 Hz at 1 kHz).
    pub exchange_every: u32,
    /// Feedback staleness limit, ns.
    pub feedback_timeout_ns: u64,
    /// The arms driven.
    pub arms: Vec<ArmSide>,
    /// Where each joint's spring and damper are closed.
    pub impedance_loop: ImpedanceLoop,
}

impl Default for ArmCoreConfig {
    fn default() -> Self {
        ArmCoreConfig {
            period_ns: MS,
            exchange_every: 5,
            feedback_timeout_ns: 20 * MS,
            arms: ArmSide::BOTH.to_vec(),
            impedance_loop: ImpedanceLoop::default(),
        }
    }
}

/// Where each joint's spring `k (q_ref − q)` and damper `− d q̇` are closed (see the module
/// docs, "Where the loop is closed").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ImpedanceLoop {
    /// In the joint modules, at their own rate on their own measurements: the host sends
    /// each joint its gains ([`JointGains`]) and, at the exchange rate, only the gravity
    /// compensation as the commanded torque. The default.
    #[default]
    Modules,
    /// On this host, at the exchange rate on the exchanged feedback: the modules are torque
    /// actuators (zero gains) and the commanded torque is the whole law.
    Host,
}

/// What became of one arm this tick (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArmHealth {
    /// Impedance torques out, every joint following: joint states published.
    Following,
    /// Impedance torques out, some joint not enabled yet.
    Enabling,
    /// Some joint's feedback is missing or too old.
    Stale,
    /// Some joint's heartbeat is silent.
    DeviceSilent,
    /// Some joint reports a fault.
    DeviceFault,
    /// The law or the encoder refused.
    ControlFault,
    /// The e-stop is latched.
    EStopped,
}

impl ArmHealth {
    fn commands_torque(self) -> bool {
        matches!(self, ArmHealth::Following | ArmHealth::Enabling)
    }
}

#[derive(Debug, Clone)]
struct Joint {
    node: NodeId,
    feedback: Option<JointFeedback>,
    rx_ns: u64,
    /// Heard since the arm's last joint state.
    new: bool,
    /// Its last heartbeat said operational.
    operational: bool,
    last_reset_ns: Option<u64>,
}

#[derive(Debug, Clone)]
struct Arm {
    side: ArmSide,
    ctl: ImpedanceController,
    joints: Vec<Joint>,
    /// The whole law's torques this tick.
    tau_nm: Vec<f64>,
    /// Their gravity compensation alone (what goes out when the modules close the loop).
    feedforward_nm: Vec<f64>,
    /// The gains changed since they last went out: send them on the next exchange.
    gains_changed: bool,
    health: ArmHealth,
}

/// One tick's output.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ArmTick {
    /// Frames to send now, in order.
    pub frames: Vec<CanFrame>,
    /// Joint states to publish (headers to be stamped).
    pub joint_states: Vec<JointState>,
    /// This tick was a CAN exchange.
    pub exchanged: bool,
    /// No later tick before this time sends a frame, whatever the core hears meanwhile
    /// (frames, e-stops, parameters), as long as ticks are at least `period_ns` apart: the
    /// next exchange tick, or the next heartbeat if that comes first. Lockstep simulation
    /// steps the bus up to it without waiting for the node (docs/NODES.md).
    pub quiet_until_ns: u64,
}

/// Feedback → torque logic of the arm node (both arms, one CAN host id).
#[derive(Debug, Clone)]
pub struct ArmCore {
    config: ArmCoreConfig,
    arms: Vec<Arm>,
    monitor: Option<HostMonitor>,
    ticks: u64,
    next_slow_ns: u64,
    heartbeat_counter: u8,
    estop_latched: bool,
    estop_frames_due: bool,
    start_frames_due: bool,
    counters: Counters,
}

fn placeholder() -> NodeName {
    NodeName::new("arm").unwrap_or_else(|_| unreachable!("\"arm\" is a valid node name"))
}

fn refused(e: impl std::fmt::Display) -> ParamError {
    ParamError::Refused(e.to_string())
}

impl ArmCore {
    /// A core for the configured arms of `robot`.
    pub fn new(robot: &RobotDescription, config: ArmCoreConfig) -> Result<Self, String> {
        let mut arms = Vec::new();
        for side in &config.arms {
            let desc = robot.arms.get(*side);
            let model =
                ArmModel::new(desc, robot.gravity_mps2).map_err(|e| format!("{side} arm: {e}"))?;
            let joints = desc
                .joints
                .iter()
                .map(|j| {
                    NodeId::new(j.can_node)
                        .map(|node| Joint {
                            node,
                            feedback: None,
                            rx_ns: 0,
                            new: false,
                            operational: false,
                            last_reset_ns: None,
                        })
                        .map_err(|e| format!("{side} arm joint {}: {e}", j.name))
                })
                .collect::<Result<Vec<_>, _>>()?;
            arms.push(Arm {
                side: *side,
                tau_nm: vec![0.0; joints.len()],
                feedforward_nm: vec![0.0; joints.len()],
                gains_changed: false,
                ctl: ImpedanceController::new(model),
                joints,
                health: ArmHealth::Stale,
            });
        }
        if config.exchange_every == 0 {
            return Err("exchange_every must be >= 1".into());
        }
        if config.impedance_loop == ImpedanceLoop::Modules {
            // The modules are told the reference in a JointGains frame: every angle the
            // reference may be set to (the joint's range) must fit it.
            for (side, arm) in config.arms.iter().map(|s| (s, robot.arms.get(*s))) {
                for j in &arm.joints {
                    for reference_rad in [j.limits.min_rad, j.limits.max_rad] {
                        let gains = JointGains {
                            stiffness_nm_per_rad: j.impedance.stiffness_nm_per_rad,
                            damping_nms_per_rad: j.impedance.damping_nms_per_rad,
                            reference_rad,
                        };
                        let node = NodeId::new(j.can_node).map_err(|e| e.to_string())?;
                        gains.encode(node).map_err(|e| {
                            format!(
                                "{side} arm joint {}: the joint modules cannot be given its \
                                 impedance ({e}); set `impedance_loop = \"host\"`",
                                j.name
                            )
                        })?;
                    }
                }
            }
        }
        Ok(ArmCore {
            config,
            arms,
            monitor: None,
            ticks: 0,
            next_slow_ns: 0,
            heartbeat_counter: 0,
            estop_latched: false,
            estop_frames_due: false,
            start_frames_due: false,
            counters: Counters::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ArmCoreConfig {
        &self.config
    }

    /// The core's counters (`can.*`, `arm.*`).
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// The verdict of `side` at the last tick (`None`: not driven).
    pub fn health(&self, side: ArmSide) -> Option<ArmHealth> {
        self.arms.iter().find(|a| a.side == side).map(|a| a.health)
    }

    /// The last torques computed for `side` (zero while not commanding).
    pub fn torques_nm(&self, side: ArmSide) -> Option<&[f64]> {
        self.arms
            .iter()
            .find(|a| a.side == side)
            .map(|a| a.tau_nm.as_slice())
    }

    /// Whether the e-stop is latched.
    pub fn estop_latched(&self) -> bool {
        self.estop_latched
    }

    /// An e-stop message (engage: obeyed even if late; reset: the caller checks freshness).
    pub fn on_estop(&mut self, e: &EStop) {
        match e.action {
            EStopAction::Engage => {
                if !self.estop_latched {
                    self.counters.incr("estop.engaged");
                }
                self.estop_latched = true;
                self.estop_frames_due = true;
            }
            EStopAction::Reset => {
                if self.estop_latched {
                    self.counters.incr("estop.resets");
                    self.start_frames_due = true;
                }
                self.estop_latched = false;
            }
        }
    }

    /// A frame from the bus, received at `now_ns`.
    pub fn on_can_frame(&mut self, frame: &CanFrame, now_ns: u64) {
        self.counters.incr(names::CAN_RX_FRAMES);
        self.monitor(now_ns).observe(frame, now_ns);
        match decode_any(frame) {
            Ok(AnyFrame::JointFeedback(node, fb)) => {
                for j in self.arms.iter_mut().flat_map(|a| a.joints.iter_mut()) {
                    if j.node == node {
                        j.feedback = Some(fb);
                        j.rx_ns = now_ns;
                        j.new = true;
                    }
                }
            }
            // A module that was operational and no longer is may have rebooted (its gains
            // back to zero): it hears them again on the next exchange. (One that boots after
            // this node started has them within 100 ms, from the 10 Hz refresh.)
            Ok(AnyFrame::Heartbeat(node, hb)) => {
                let operational = hb.state == NodeState::Operational;
                let mut dropped_out = false;
                for j in self.arms.iter_mut().flat_map(|a| a.joints.iter_mut()) {
                    if j.node == node {
                        dropped_out |= j.operational && !operational;
                        j.operational = operational;
                    }
                }
                if dropped_out {
                    self.resend_gains_of(node);
                }
            }
            Ok(_) => {}
            Err(_) => self.counters.incr(names::CAN_RX_INVALID),
        }
    }

    /// Counts a CAN error frame.
    pub fn on_can_error(&mut self, bus_off: bool) {
        self.counters.incr(names::CAN_ERROR_FRAMES);
        if bus_off {
            self.counters.incr(names::CAN_BUS_OFF);
        }
    }

    /// The heartbeat monitor, started at the first frame or tick.
    fn monitor(&mut self, now_ns: u64) -> &mut HostMonitor {
        let monitor = match self.monitor.take() {
            Some(m) => m,
            None => HostMonitor::new(self.all_nodes(), now_ns),
        };
        self.monitor.insert(monitor)
    }

    /// The arm with the joint module `node` sends its gains on its next exchange.
    fn resend_gains_of(&mut self, node: NodeId) {
        for arm in &mut self.arms {
            if arm.joints.iter().any(|j| j.node == node) {
                arm.gains_changed = true;
            }
        }
    }

    fn all_nodes(&self) -> impl Iterator<Item = NodeId> + '_ {
        self.arms
            .iter()
            .flat_map(|a| a.joints.iter().map(|j| j.node))
    }

    /// One control tick at `now_ns`.
    pub fn tick(&mut self, now_ns: u64) -> ArmTick {
        let mut out = ArmTick::default();
        self.tick_into(now_ns, &mut out);
        out
    }

    /// [`ArmCore::tick`] into `out` (cleared first), reusing its buffers: the node keeps
    /// one `ArmTick` and the tick allocates nothing in steady state.
    pub fn tick_into(&mut self, now_ns: u64, out: &mut ArmTick) {
        for ev in self.monitor(now_ns).poll(now_ns) {
            match ev {
                MonitorEvent::Lost { node, .. } => {
                    self.counters.incr(names::CAN_DEVICE_SILENT);
                    tracing::warn!(node = node.get(), "joint module silent");
                }
                MonitorEvent::Recovered { node, .. } => {
                    tracing::info!(node = node.get(), "joint module heard again");
                    // Silent for a while: it may have lost power and its gains.
                    self.resend_gains_of(node);
                }
                MonitorEvent::Hung { node, .. } => {
                    self.counters.incr("can.device_hung");
                    tracing::warn!(node = node.get(), "joint module heartbeat counter stuck");
                }
            }
        }
        let exchanged = self
            .ticks
            .is_multiple_of(u64::from(self.config.exchange_every));
        self.ticks += 1;
        out.frames.clear();
        out.joint_states.clear();
        out.exchanged = exchanged;

        for i in 0..self.arms.len() {
            let health = self.control(i, now_ns);
            let arm = &mut self.arms[i];
            if arm.health != health {
                tracing::info!(side = %arm.side, from = ?arm.health, to = ?health, "arm state");
            }
            arm.health = health;
            if exchanged {
                self.exchange(i, &mut out.frames);
            }
            if self.arms[i].health == ArmHealth::Following {
                let arm = &mut self.arms[i];
                if arm.joints.iter().all(|j| j.new) {
                    out.joint_states.push(joint_state(arm));
                    for j in &mut arm.joints {
                        j.new = false;
                    }
                }
            }
        }
        if exchanged {
            // On the exchange ticks only, like the commands: what the host sends is a fixed
            // schedule (the e-stop's stop frames go out with the disabled commands they
            // accompany, at most `exchange_every - 1` ticks later).
            self.node_commands(now_ns, &mut out.frames);
        }
        if now_ns >= self.next_slow_ns {
            self.next_slow_ns = now_ns + (1e9 / HEARTBEAT_RATE_HZ) as u64;
            self.slow_frames(&mut out.frames);
        }
        out.quiet_until_ns = self.next_exchange_ns(now_ns).min(self.next_slow_ns);
        self.counters
            .add(names::CAN_TX_FRAMES, out.frames.len() as u64);
    }

    /// When the next exchange tick comes if ticks keep coming every period, after the tick
    /// at `now_ns` (`self.ticks` of them taken). Ticks further apart only make it later.
    fn next_exchange_ns(&self, now_ns: u64) -> u64 {
        let every = u64::from(self.config.exchange_every);
        // Tick `i` exchanges when `i % every == 0`; this one was `self.ticks - 1`.
        let next = self.ticks.div_ceil(every) * every;
        let ahead = (next + 1).saturating_sub(self.ticks);
        now_ns.saturating_add(ahead.saturating_mul(self.config.period_ns))
    }

    /// Decides the arm's verdict and computes its torques.
    fn control(&mut self, i: usize, now_ns: u64) -> ArmHealth {
        let timeout = self.config.feedback_timeout_ns;
        let monitor = self.monitor.as_ref();
        let arm = &mut self.arms[i];
        arm.tau_nm.fill(0.0);
        arm.feedforward_nm.fill(0.0);
        if self.estop_latched {
            return ArmHealth::EStopped;
        }
        if arm
            .joints
            .iter()
            .any(|j| monitor.is_some_and(|m| m.is_silent(j.node, now_ns)))
        {
            return ArmHealth::DeviceSilent;
        }
        let mut q = [0.0; 8];
        let mut qd = [0.0; 8];
        let n = arm.joints.len().min(8);
        for (k, j) in arm.joints.iter().enumerate().take(n) {
            match j.feedback {
                // Not if taken in at a later time (the clock went backward: unknown age).
                Some(fb) if crate::inbox::fresh_at(now_ns, j.rx_ns, timeout) => {
                    q[k] = fb.position_rad;
                    qd[k] = fb.velocity_radps;
                }
                _ => return ArmHealth::Stale,
            }
        }
        let heartbeat_fault = |node| {
            monitor
                .and_then(|m| m.health(node))
                .and_then(|h| h.last)
                .is_some_and(|hb| hb.state == NodeState::Fault)
        };
        if arm
            .joints
            .iter()
            .any(|j| j.feedback.is_some_and(|f| f.status.fault) || heartbeat_fault(j.node))
        {
            return ArmHealth::DeviceFault;
        }
        if arm
            .ctl
            .torques_and_feedforward_into(
                &q[..n],
                &qd[..n],
                &mut arm.tau_nm[..n],
                &mut arm.feedforward_nm[..n],
            )
            .is_err()
        {
            self.counters.incr("arm.control_faults");
            return ArmHealth::ControlFault;
        }
        let following = arm.joints.iter().all(|j| {
            j.feedback
                .is_some_and(|f| f.status.enabled && !f.status.command_timeout)
        });
        if following {
            ArmHealth::Following
        } else {
            ArmHealth::Enabling
        }
    }

    /// Appends the arm's command frames: the torques, or the safe state for the whole arm.
    fn exchange(&mut self, i: usize, frames: &mut Vec<CanFrame>) {
        let loop_in = self.config.impedance_loop;
        let arm = &mut self.arms[i];
        if arm.gains_changed {
            arm.gains_changed = false;
            frames.extend(gains_frames(arm, loop_in));
        }
        if arm.health.commands_torque() {
            // Every joint's torque or none: a refused one takes the whole arm safe.
            let start = frames.len();
            let mut refused = None;
            let torques = match loop_in {
                ImpedanceLoop::Modules => &arm.feedforward_nm,
                ImpedanceLoop::Host => &arm.tau_nm,
            };
            for (j, t) in arm.joints.iter().zip(torques) {
                let cmd = JointCommand {
                    torque_nm: *t,
                    enable: true,
                };
                match cmd.encode(j.node) {
                    Ok(f) => frames.push(f),
                    Err(e) => {
                        refused = Some(e);
                        break;
                    }
                }
            }
            match refused {
                None => return,
                Some(e) => {
                    frames.truncate(start);
                    self.counters.incr(names::CAN_TX_REFUSED);
                    tracing::error!(side = %arm.side, error = %e, "torque refused by the encoder; arm to its safe state");
                    arm.health = ArmHealth::ControlFault;
                    arm.tau_nm.fill(0.0);
                    arm.feedforward_nm.fill(0.0);
                }
            }
        }
        let off = JointCommand {
            torque_nm: 0.0,
            enable: false,
        };
        frames.extend(arm.joints.iter().filter_map(|j| off.encode(j.node).ok()));
    }

    /// E-stop stop/start frames and automatic resets after host-caused faults.
    fn node_commands(&mut self, now_ns: u64, frames: &mut Vec<CanFrame>) {
        let cmd = |action, node| {
            NodeCommand {
                action,
                target: Some(node),
            }
            .encode()
        };
        if std::mem::take(&mut self.estop_frames_due) {
            frames.extend(self.all_nodes().map(|n| cmd(NodeAction::Stop, n)));
        }
        let loop_in = self.config.impedance_loop;
        if std::mem::take(&mut self.start_frames_due) {
            frames.extend(self.all_nodes().map(|n| cmd(NodeAction::Start, n)));
            // Started modules get their gains with the start, not up to 100 ms later.
            for arm in &mut self.arms {
                arm.gains_changed = false;
                frames.extend(gains_frames(arm, loop_in));
            }
        }
        if self.estop_latched {
            return;
        }
        let timeout = self.config.feedback_timeout_ns;
        let monitor = self.monitor.as_ref();
        let mut restarted = Vec::new();
        for j in self.arms.iter_mut().flat_map(|a| a.joints.iter_mut()) {
            let host_caused = monitor
                .and_then(|m| m.health(j.node))
                .and_then(|h| h.last)
                .is_some_and(|hb| {
                    hb.state == NodeState::Fault
                        && matches!(hb.fault, FaultCode::CommandTimeout | FaultCode::HostSilent)
                });
            let fresh = j.feedback.is_some() && crate::inbox::fresh_at(now_ns, j.rx_ns, timeout);
            let due = j
                .last_reset_ns
                .is_none_or(|t| now_ns.saturating_sub(t) >= RESET_INTERVAL_NS);
            if host_caused && fresh && due {
                j.last_reset_ns = Some(now_ns);
                self.counters.incr("arm.fault_resets");
                tracing::warn!(
                    node = j.node.get(),
                    "joint module faulted by host silence: reset and start"
                );
                frames.push(cmd(NodeAction::ResetFault, j.node));
                frames.push(cmd(NodeAction::Start, j.node));
                restarted.push(j.node);
            }
        }
        // A reset module's gains go out with its start.
        for arm in &self.arms {
            for (k, j) in arm.joints.iter().enumerate() {
                if restarted.contains(&j.node) {
                    frames.extend(gains_frame(arm, k, loop_in));
                }
            }
        }
    }

    /// Heartbeat and the joints' gains (zero when the host closes the loop), at 10 Hz.
    fn slow_frames(&mut self, frames: &mut Vec<CanFrame>) {
        let hb = Heartbeat {
            state: if self.estop_latched {
                NodeState::Stopped
            } else {
                NodeState::Operational
            },
            fault: FaultCode::None,
            counter: self.heartbeat_counter,
        };
        self.heartbeat_counter = self.heartbeat_counter.wrapping_add(1);
        if let Ok(f) = hb.encode(TORSO_HOST) {
            frames.push(f);
        }
        let loop_in = self.config.impedance_loop;
        for arm in &mut self.arms {
            arm.gains_changed = false;
            frames.extend(gains_frames(arm, loop_in));
        }
        if self.estop_latched {
            // The e-stop's CAN side repeats the stop while latched.
            let stop = |node| {
                NodeCommand {
                    action: NodeAction::Stop,
                    target: Some(node),
                }
                .encode()
            };
            frames.extend(self.all_nodes().map(stop));
        }
    }

    /// The frames sent at shutdown: every joint to its safe state.
    pub fn shutdown_frames(&self) -> Vec<CanFrame> {
        let off = JointCommand {
            torque_nm: 0.0,
            enable: false,
        };
        self.all_nodes()
            .filter_map(|n| off.encode(n).ok())
            .collect()
    }

    fn joint_param(&self, name: &str) -> Option<(usize, usize, &'static str)> {
        // impedance.<side>.<joint>.<field>
        let rest = name.strip_prefix("impedance.")?;
        let (side, rest) = rest.split_once('.')?;
        let (joint, field) = rest.split_once('.')?;
        let a = self.arms.iter().position(|a| a.side.as_str() == side)?;
        let j = self.arms[a]
            .ctl
            .model()
            .joints()
            .iter()
            .position(|d| d.name == joint)?;
        let field = [
            "stiffness_nm_per_rad",
            "damping_nms_per_rad",
            "reference_rad",
        ]
        .into_iter()
        .find(|f| *f == field)?;
        Some((a, j, field))
    }
}

/// The [`JointGains`] frames of an arm's joints: the controller's gains and references when
/// the modules close the loop, zero (torque actuators) when the host does. Every value the
/// node accepts fits the frame (stiffness ≤ 100 N·m/rad, damping ≤ 10 N·m·s/rad, a
/// reference within the joint's limits, which [`ArmCore::new`] checks the frame carries);
/// a frame that would not encode is not sent, so the module keeps the gains it had.
fn gains_frames(arm: &Arm, loop_in: ImpedanceLoop) -> impl Iterator<Item = CanFrame> + '_ {
    (0..arm.joints.len()).filter_map(move |k| gains_frame(arm, k, loop_in))
}

/// The [`JointGains`] frame of the arm's joint `k` (see [`gains_frames`]).
fn gains_frame(arm: &Arm, k: usize, loop_in: ImpedanceLoop) -> Option<CanFrame> {
    let gains = match loop_in {
        ImpedanceLoop::Host => JointGains::default(),
        ImpedanceLoop::Modules => JointGains {
            stiffness_nm_per_rad: arm.ctl.gains()[k].stiffness_nm_per_rad,
            damping_nms_per_rad: arm.ctl.gains()[k].damping_nms_per_rad,
            reference_rad: arm.ctl.reference_rad()[k],
        },
    };
    gains.encode(arm.joints[k].node).ok()
}

fn joint_state(arm: &Arm) -> JointState {
    let mut js = JointState {
        header: Header::new(placeholder(), 0, 0),
        side: arm.side,
        position_rad: JointValues::new(),
        velocity_radps: JointValues::new(),
        torque_nm: JointValues::new(),
    };
    // An arm has at most MAX_JOINTS joints (the description is checked against it).
    for fb in arm.joints.iter().map(|j| j.feedback.unwrap_or_default()) {
        let _ = js.position_rad.try_push(fb.position_rad);
        let _ = js.velocity_radps.try_push(fb.velocity_radps);
        let _ = js.torque_nm.try_push(fb.torque_nm);
    }
    js
}

impl Params for ArmCore {
    fn param_names(&self) -> Vec<String> {
        let mut v = vec!["impedance.gravity_compensation".to_owned()];
        for a in &self.arms {
            for j in a.ctl.model().joints() {
                for f in [
                    "stiffness_nm_per_rad",
                    "damping_nms_per_rad",
                    "reference_rad",
                ] {
                    v.push(format!("impedance.{}.{}.{f}", a.side.as_str(), j.name));
                }
            }
        }
        v
    }

    fn get_param(&self, name: &str) -> Option<ParamValue> {
        if name == "impedance.gravity_compensation" {
            return Some(ParamValue::Bool(
                self.arms.iter().all(|a| a.ctl.gravity_compensation()),
            ));
        }
        let (a, j, field) = self.joint_param(name)?;
        let ctl = &self.arms[a].ctl;
        Some(ParamValue::F64(match field {
            "stiffness_nm_per_rad" => ctl.gains()[j].stiffness_nm_per_rad,
            "damping_nms_per_rad" => ctl.gains()[j].damping_nms_per_rad,
            _ => ctl.reference_rad()[j],
        }))
    }

    fn set_param(&mut self, name: &str, value: &ParamValue) -> Result<(), ParamError> {
        if name == "impedance.gravity_compensation" {
            let on = as_bool(name, value)?;
            for a in &mut self.arms {
                a.ctl.set_gravity_compensation(on);
            }
            return Ok(());
        }
        let Some((a, j, field)) = self.joint_param(name) else {
            return Err(ParamError::Unknown(name.to_owned()));
        };
        let v = as_f64(name, value)?;
        let ctl = &mut self.arms[a].ctl;
        let g = ctl.gains()[j];
        let set = match field {
            "stiffness_nm_per_rad" => ctl
                .set_gains(
                    j,
                    ImpedanceGains {
                        stiffness_nm_per_rad: check_range(name, v, 0.0, 100.0)?,
                        ..g
                    },
                )
                .map_err(refused),
            "damping_nms_per_rad" => ctl
                .set_gains(
                    j,
                    ImpedanceGains {
                        damping_nms_per_rad: check_range(name, v, 0.0, 10.0)?,
                        ..g
                    },
                )
                .map_err(refused),
            _ => ctl.set_reference_rad(j, v).map_err(refused),
        };
        if set.is_ok() {
            // The modules hear of it on the next exchange (and every 10 Hz refresh after).
            self.arms[a].gains_changed = true;
        }
        set
    }
}

#[cfg(test)]
mod tests;

//! The base node's logic, with no Zenoh, no tokio and no clock of its own: commands and
//! wheel feedback go in with their receive times, wheel command frames and the base state
//! come out. Testable with recorded inputs.
//!
//! # Safety behaviour
//!
//! - **Arbitration**: each source keeps its last valid command. A source is *live* while
//!   `now − t_ref ≤ timeout(source)`, with `t_ref = min(receive time, header stamp)` so a
//!   delayed message cannot extend its own life. The live source with the highest
//!   [`CmdSource::priority`] is obeyed; the others are ignored, not summed.
//! - **Limits**: the obeyed command goes through [`TwistLimits::apply_command`] (speed, yaw
//!   rate, ICR zone, turning radius), then the [`SteeringController`] (rate and acceleration
//!   limits, reorientation state machine). A command with no translation and a yaw rate is
//!   a deliberate rotation on the spot (the spin gesture, the gamepad's turn stick): the
//!   turning-radius limit governs turns while translating and never applies to it
//!   (docs/PROTOCOL.md, "Rotation on the spot").
//! - **Watchdog**: when no source is live, the wheels must be at zero speed quickly. The
//!   controller's own drive-acceleration limit (0.8 m/s² on IRL-1) would take ~0.6 s from
//!   full speed, so the watchdog stop bypasses it: headings frozen, every wheel speed scaled
//!   by the same factor falling linearly to zero over `stop_ramp` (the body keeps its ICR
//!   while it stops). A trip happens at the first step after `t_ref + watchdog`, at most one
//!   period `P` later, and the ramp's last nonzero sample is one period before its end, so
//!   **zero speed is commanded at most `watchdog + P + stop_ramp` after the last valid
//!   command** (100 + 10 + 50 = 160 ms by default). [`BaseCoreConfig::validate`] refuses
//!   any setting where that exceeds [`STOP_BOUND_NS`] − [`JITTER_ALLOWANCE_NS`] (190 ms),
//!   keeping 10 ms for scheduling jitter below the 200 ms bar. A trip's stop completes
//!   before new commands are obeyed (they need to be fresh after it anyway).
//! - **E-stop**: `Engage` zeroes the speeds in the same step and latches (power stages
//!   disabled, headings held); only `Reset` clears it, and motion then needs commands stamped
//!   after the reset (every source's slot is cleared).
//! - **Start**: a new core is Stopped with no command; it adopts the measured headings from
//!   the first full wheel feedback while still stopped.
//! - **Wheel-module supervision**: each wheel module is watched from the first frame the
//!   base hears from it (feedback or heartbeat: a module sends feedback at its feedback rate
//!   and a heartbeat at 10 Hz). A watched module heard nothing from for longer than
//!   `wheel_timeout` (300 ms, three heartbeat periods, as the protocol's heartbeat timeout),
//!   or the base's own CAN controller going bus-off, **latches a wheel fault**: from that
//!   step on every wheel is commanded zero speed at its last heading (power stages left on,
//!   so the modules brake), every command source is ignored and cleared, and the state
//!   reads `Stopped`. A base with one wheel gone cannot follow any body twist (the others
//!   would drag it), so the stop is immediate, not ramped. Only an e-stop `Reset` clears
//!   the latch, and only if every watched module has been heard within the timeout (else the
//!   reset is refused and counted); motion then needs commands stamped after the reset.
//!   Until every module has been heard at least once the base obeys no command (counted as
//!   `cmd_vel.ignored_wheels_unheard`), and a module not heard within `wheel_timeout` of the
//!   core's first step is reported `Missing` (state, counter, log): a base started with a
//!   device missing says so and never drives the others against it. `Missing` is not
//!   latched: a module heard for the first time is a start-up (the modules powered after
//!   the host), not an intermittent one, and nothing was obeyed before it, so the base drives
//!   on the first fresh commands once every module has been heard.
//!   A step that comes longer than `wheel_timeout` after the base's previous one (the base
//!   itself frozen or starved: it was not commanding the modules, so their silence meanwhile
//!   is its own) stops the wheels at once, clears every command, and restarts supervision as
//!   at start-up (counter `base.own_stall`) instead of latching a fault on every module.
//!   A module that is heard but reports a fault *caused by the host* (`CommandTimeout`,
//!   `HostSilent`: this host's frames were late, e.g. a stalled process) is sent
//!   reset-fault + start, at most once a second per module, while no e-stop or wheel fault
//!   is latched; it then follows the current commands (zero while stopped). Other faults
//!   are left to the operator.
//! - **Odometry**: integrated only from fresh feedback: every wheel's latest feedback frame
//!   must be no older than `odometry_max_age` (50 ms, ten 200 Hz feedback periods). Otherwise
//!   the pose is held, the measured twist reads zero and the state says `stale`; integration
//!   resumes from the first step with fresh feedback again, without integrating the gap.
//! - **Output check**: every wheel command is checked finite and inside the wheel's limits
//!   before encoding, and encoding refuses what does not fit the frame; on any refusal the
//!   whole batch is replaced by a stop (zero speed, last sent headings).

mod event_loop;
pub use event_loop::{BaseLoop, BaseStepOut};

use handguide_control::guidance::{Twist2, TwistLimits};
use handguide_control::steering::{
    Odometry, Pose2, SteeringConfig, SteeringController, SteeringGeometry, SteeringState,
    WHEEL_COUNT, WheelFeedback as OdomFeedback,
};
use handguide_protocol::can::heartbeat::HEARTBEAT_RATE_HZ;
use handguide_protocol::can::{
    AnyFrame, BASE_HOST, CanFrame, DeviceFrame, FaultCode, Heartbeat, NodeAction, NodeCommand,
    NodeId, NodeState, WheelCommand, WheelFeedback, decode_any,
};
use handguide_protocol::msg::diag::names;
use handguide_protocol::msg::{
    self, CmdSource, CmdVel, EStop, EStopAction, ParamValue, SteeringMode,
};
use handguide_protocol::robot::RobotDescription;
use handguide_protocol::{Header, NodeName};

use crate::inbox::Counters;
use crate::params::{ParamError, Params, as_bool, as_f64, check_range};

const MS: u64 = 1_000_000;
/// docs/DESIGN.md §9: zero wheel speed commanded within this of the last valid command.
pub const STOP_BOUND_NS: u64 = 200 * MS;
/// Scheduling jitter kept in reserve below [`STOP_BOUND_NS`].
pub const JITTER_ALLOWANCE_NS: u64 = 10 * MS;
/// Largest watchdog accepted.
pub const MAX_WATCHDOG_NS: u64 = 200 * MS;
/// Counter: reset-fault + start sent to a wheel module faulted by host silence.
pub const WHEEL_FAULT_RESETS: &str = "base.wheel_fault_resets";
/// Least time between two resets of one module.
const RESET_INTERVAL_NS: u64 = 1_000 * MS;
/// Counter: wheel faults latched (silent module or bus-off).
pub const WHEEL_FAULTS: &str = "base.wheel_faults";
/// Default [`BaseCoreConfig::odometry_max_age_ns`]: ten feedback periods of a 200 Hz module.
pub const DEFAULT_ODOMETRY_MAX_AGE_NS: u64 = 50 * MS;
/// Counter: commands ignored because some wheel module has not been heard from yet.
pub const IGNORED_WHEELS_UNHEARD: &str = "cmd_vel.ignored_wheels_unheard";
/// Counter: times a wheel module was found missing (never heard past the start-up grace).
pub const WHEEL_MISSING: &str = "base.wheel_missing";
/// Counter: steps whose time was earlier than the previous step's.
pub const CLOCK_BACKWARD: &str = "base.clock_backward";
/// Counter: steps that came longer than `wheel_timeout` after the previous one (the base
/// itself was stalled: frozen, starved, suspended); wheel supervision restarted.
pub const OWN_STALL: &str = "base.own_stall";
/// Counter: steps at which the odometry was held for stale feedback.
pub const ODOMETRY_STALE_STEPS: &str = "base.odometry_stale_steps";
/// Counter: e-stop resets refused because a wheel module is still silent.
pub const WHEEL_FAULT_RESET_REFUSED: &str = "base.wheel_fault_reset_refused";
/// Counter: `ResetFault` + `Start` sent to a wheel module in a fault of its own, on an
/// operator's e-stop reset.
pub const MODULE_FAULT_RESETS: &str = "base.module_fault_resets";

/// Why the base latched a wheel-module stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WheelFault {
    /// A wheel module was not heard from for longer than the wheel timeout.
    Silent {
        /// Its CAN node.
        node: NodeId,
        /// How long it had been silent when noticed.
        silent_ns: u64,
    },
    /// A wheel module was never heard from within the wheel timeout of the first step (not
    /// latched: it clears when the module is first heard).
    Missing {
        /// Its CAN node.
        node: NodeId,
    },
    /// The base's own CAN controller went bus-off.
    BusOff,
    /// A wheel module reported a fault of its own (its heartbeat's state `Fault` with a code
    /// this host did not cause: a bus error, an encoder error, over-temperature, ...): it
    /// went to its safe state (zero drive, steering held), so the others would drag it.
    Module {
        /// Its CAN node.
        node: NodeId,
        /// What it reported.
        fault: FaultCode,
    },
}

/// `ResetFault` then `Start`, addressed to one module: what brings a faulted module back.
fn reset_and_start(node: NodeId) -> [CanFrame; 2] {
    [NodeAction::ResetFault, NodeAction::Start].map(|action| {
        NodeCommand {
            action,
            target: Some(node),
        }
        .encode()
    })
}

impl WheelFault {
    /// How the base state reports it.
    pub fn report(&self) -> msg::WheelFaultState {
        use msg::{WheelFaultKind as K, WheelFaultState as S};
        match *self {
            WheelFault::Silent { node, .. } => S {
                kind: K::Silent,
                can_node: Some(node.get()),
            },
            WheelFault::Missing { node } => S {
                kind: K::Missing,
                can_node: Some(node.get()),
            },
            WheelFault::BusOff => S {
                kind: K::BusOff,
                can_node: None,
            },
            WheelFault::Module { node, .. } => S {
                kind: K::Module,
                can_node: Some(node.get()),
            },
        }
    }
}

/// What the core needs to know, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct BaseCoreConfig {
    /// Control period `P`.
    pub period_ns: u64,
    /// No live source for longer than this trips the watchdog (≤ 200 ms).
    pub watchdog_ns: u64,
    /// Per-source timeout, in [`CmdSource::ALL`] order; each ≤ `watchdog_ns`.
    pub source_timeout_ns: [u64; 4],
    /// Duration of the watchdog's stop ramp.
    pub stop_ramp_ns: u64,
    /// Command envelope.
    pub limits: TwistLimits,
    /// Steering options.
    pub steering: SteeringConfig,
    /// A watched wheel module silent for longer than this latches a wheel fault (as does
    /// one never heard this long after the first step).
    pub wheel_timeout_ns: u64,
    /// Odometry integrates only while every wheel's latest feedback is at most this old.
    pub odometry_max_age_ns: u64,
}

/// A core configuration that would break a safety bound.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BaseConfigError {
    /// A field is out of range.
    #[error("base config `{field}`: {reason}")]
    Invalid {
        /// The field.
        field: &'static str,
        /// Why.
        reason: String,
    },
    /// The robot description does not fit the base.
    #[error("robot description: {0}")]
    Robot(String),
}

fn invalid(field: &'static str, reason: String) -> BaseConfigError {
    BaseConfigError::Invalid { field, reason }
}

impl BaseCoreConfig {
    /// Defaults for a robot: 100 Hz, 100 ms watchdog for every source, 50 ms stop ramp, the
    /// description's limits, default steering.
    pub fn for_robot(robot: &RobotDescription) -> Result<Self, BaseConfigError> {
        let limits = TwistLimits::from_description(&robot.limits, &robot.guidance)
            .map_err(|e| BaseConfigError::Robot(e.to_string()))?;
        Ok(BaseCoreConfig {
            period_ns: 10 * MS,
            watchdog_ns: 100 * MS,
            source_timeout_ns: [100 * MS; 4],
            stop_ramp_ns: 50 * MS,
            limits,
            steering: SteeringConfig::default(),
            wheel_timeout_ns: handguide_protocol::can::heartbeat::HEARTBEAT_TIMEOUT_NS,
            odometry_max_age_ns: DEFAULT_ODOMETRY_MAX_AGE_NS,
        })
    }

    /// Worst-case time from the last valid command to zero commanded speed (see the module
    /// docs): `watchdog + period + stop_ramp`.
    pub fn stop_bound_ns(&self) -> u64 {
        // Saturating: a huge setting must fail the bound, not wrap around under it (with
        // wrapping arithmetic a 2^64 ms ramp summed to ~110 ms and passed validation, and the
        // watchdog's stop would never have ended).
        self.watchdog_ns
            .saturating_add(self.period_ns)
            .saturating_add(self.stop_ramp_ns)
    }

    /// Checks every bound.
    pub fn validate(&self) -> Result<(), BaseConfigError> {
        if !(MS..=50 * MS).contains(&self.period_ns) {
            return Err(invalid(
                "period",
                format!("{} ns is outside 1..=50 ms", self.period_ns),
            ));
        }
        if self.watchdog_ns == 0 || self.watchdog_ns > MAX_WATCHDOG_NS {
            return Err(invalid(
                "watchdog_ms",
                format!("{} ms must be in 1..=200", self.watchdog_ns / MS),
            ));
        }
        for (s, t) in CmdSource::ALL.iter().zip(self.source_timeout_ns) {
            if t == 0 || t > self.watchdog_ns {
                return Err(invalid(
                    "source_timeout_ms",
                    format!("{s}: {} ms must be in 1..=watchdog_ms", t / MS),
                ));
            }
        }
        if self.stop_ramp_ns < self.period_ns {
            return Err(invalid(
                "stop_ramp_ms",
                "must be at least one control period".into(),
            ));
        }
        let bound = self.stop_bound_ns();
        if bound > STOP_BOUND_NS - JITTER_ALLOWANCE_NS {
            return Err(invalid(
                "watchdog_ms",
                format!(
                    "watchdog + period + stop_ramp = {} ms exceeds {} ms (200 ms bar minus \
                     10 ms jitter allowance)",
                    bound / MS,
                    (STOP_BOUND_NS - JITTER_ALLOWANCE_NS) / MS
                ),
            ));
        }
        if self.wheel_timeout_ns < 2 * self.period_ns || self.wheel_timeout_ns > 2_000 * MS {
            return Err(invalid(
                "wheel_timeout",
                format!(
                    "{} ms must be in [2 control periods, 2000 ms]",
                    self.wheel_timeout_ns / MS
                ),
            ));
        }
        if self.odometry_max_age_ns < 2 * self.period_ns
            || self.odometry_max_age_ns > self.wheel_timeout_ns
        {
            return Err(invalid(
                "odometry_max_age",
                format!(
                    "{} ms must be in [2 control periods, wheel_timeout]",
                    self.odometry_max_age_ns / MS
                ),
            ));
        }
        self.limits
            .validate()
            .map_err(|e| invalid("limits", e.to_string()))?;
        self.steering
            .validate()
            .map_err(|e| invalid("steering", e.to_string()))
    }
}

fn source_index(s: CmdSource) -> usize {
    match s {
        CmdSource::Teleop => 0,
        CmdSource::Guide => 1,
        CmdSource::Nav => 2,
        CmdSource::Scripted => 3,
    }
}

#[derive(Debug, Clone, Copy)]
struct Slot {
    twist: Twist2,
    t_ref_ns: u64,
}

#[derive(Debug, Clone, Copy)]
struct StopRamp {
    start_ns: u64,
    drive0_mps: [f64; WHEEL_COUNT],
    steer_rad: [f64; WHEEL_COUNT],
}

/// One step's result.
#[derive(Debug, Clone, PartialEq)]
pub struct BaseOutput {
    /// The wheel commands sent, in description order (after the output check).
    pub commands: [WheelCommand; WHEEL_COUNT],
    /// Their frames, then a heartbeat frame when one is due.
    pub frames: Vec<CanFrame>,
    /// Mode after the step.
    pub mode: SteeringMode,
    /// The source obeyed this step.
    pub active_source: Option<CmdSource>,
    /// The watchdog's stop ramp is running (or just finished this step).
    pub watchdog_stopping: bool,
    /// The checked commands were refused and a stop was sent instead.
    pub refused: bool,
    /// A wheel fault latched in this very step, or a module found missing in it (the node
    /// logs it).
    pub new_wheel_fault: Option<WheelFault>,
}

/// The base's pure core.
#[derive(Debug, Clone)]
pub struct BaseCore {
    config: BaseCoreConfig,
    /// The limits the core was built with: run-time parameters may lower the envelope and
    /// raise it back, never above these.
    ceiling: TwistLimits,
    geometry: SteeringGeometry,
    controller: SteeringController,
    wheel_nodes: [NodeId; WHEEL_COUNT],
    slots: [Option<Slot>; 4],
    estop_latched: bool,
    reset_stamp_ns: Option<u64>,
    ramp: Option<StopRamp>,
    was_live: bool,
    last_step_ns: Option<u64>,
    last_sent: [WheelCommand; WHEEL_COUNT],
    feedback: [Option<WheelFeedback>; WHEEL_COUNT],
    /// A feedback frame arrived since the last step.
    feedback_new: [bool; WHEEL_COUNT],
    /// The step at which each wheel's latest feedback was taken in.
    feedback_at_ns: [Option<u64>; WHEEL_COUNT],
    /// The step of the last odometry integration (None: start, or after a stale gap).
    odometry_last_ns: Option<u64>,
    odometry_status: msg::OdometryStatus,
    /// The first step (the start of the never-heard grace).
    start_ns: Option<u64>,
    heard: [bool; WHEEL_COUNT],
    host_fault: [bool; WHEEL_COUNT],
    /// A module's own fault (one this host did not cause), as its latest heartbeat said.
    module_fault: [Option<FaultCode>; WHEEL_COUNT],
    /// Heartbeats heard from each module (wrapping): dates a confirmation after a reset.
    heartbeats: [u32; WHEEL_COUNT],
    /// After an operator's reset of a module's own fault: the module's heartbeat count when
    /// the reset was sent. Nothing is driven until two newer heartbeats have come (the first
    /// may have left the module before the reset reached it) and the latest says healthy.
    module_reset: [Option<u32>; WHEEL_COUNT],
    /// `ResetFault` + `Start` to send to these modules at the next step.
    send_module_reset: [bool; WHEEL_COUNT],
    last_reset_ns: [Option<u64>; WHEEL_COUNT],
    last_heard_ns: [Option<u64>; WHEEL_COUNT],
    wheel_fault: Option<WheelFault>,
    /// A module never heard, past the start-up grace (reported, not latched).
    missing: Option<WheelFault>,
    pending_bus_off: bool,
    headings_synced: bool,
    ever_commanded: bool,
    odometry: Odometry,
    twist: Twist2,
    active: Option<CmdSource>,
    mode: SteeringMode,
    next_heartbeat_ns: u64,
    heartbeat_counter: u8,
    counters: Counters,
}

impl BaseCore {
    /// A stopped core for `robot`'s base.
    pub fn new(robot: &RobotDescription, config: BaseCoreConfig) -> Result<Self, BaseConfigError> {
        config.validate()?;
        let geometry = SteeringGeometry::from_description(&robot.base)
            .map_err(|e| BaseConfigError::Robot(e.to_string()))?;
        let controller = SteeringController::new(geometry.clone(), config.steering)
            .map_err(|e| BaseConfigError::Robot(e.to_string()))?;
        let mut wheel_nodes = [BASE_HOST; WHEEL_COUNT];
        for (slot, w) in wheel_nodes.iter_mut().zip(&robot.base.wheels) {
            *slot = NodeId::new(w.can_node).map_err(|e| BaseConfigError::Robot(e.to_string()))?;
        }
        let steer = *controller.steer_rad();
        Ok(BaseCore {
            ceiling: config.limits,
            config,
            geometry,
            controller,
            wheel_nodes,
            slots: [None; 4],
            estop_latched: false,
            reset_stamp_ns: None,
            ramp: None,
            was_live: false,
            last_step_ns: None,
            last_sent: steer.map(|s| WheelCommand {
                steer_rad: s,
                drive_mps: 0.0,
                enable: true,
            }),
            feedback: [None; WHEEL_COUNT],
            feedback_new: [false; WHEEL_COUNT],
            feedback_at_ns: [None; WHEEL_COUNT],
            odometry_last_ns: None,
            odometry_status: msg::OdometryStatus::NoFeedback,
            start_ns: None,
            heard: [false; WHEEL_COUNT],
            host_fault: [false; WHEEL_COUNT],
            module_fault: [None; WHEEL_COUNT],
            heartbeats: [0; WHEEL_COUNT],
            module_reset: [None; WHEEL_COUNT],
            send_module_reset: [false; WHEEL_COUNT],
            last_reset_ns: [None; WHEEL_COUNT],
            last_heard_ns: [None; WHEEL_COUNT],
            wheel_fault: None,
            missing: None,
            pending_bus_off: false,
            headings_synced: false,
            ever_commanded: false,
            odometry: Odometry::new(Pose2::ORIGIN, f64::INFINITY),
            twist: Twist2::ZERO,
            active: None,
            mode: SteeringMode::Stopped,
            next_heartbeat_ns: 0,
            heartbeat_counter: 0,
            counters: Counters::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &BaseCoreConfig {
        &self.config
    }

    /// The core's own counters (watchdog trips, CAN, refusals).
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// Whether the e-stop is latched.
    pub fn estop_latched(&self) -> bool {
        self.estop_latched
    }

    /// Whether the odometry was integrated at the last step.
    pub fn odometry_status(&self) -> msg::OdometryStatus {
        self.odometry_status
    }

    /// A wheel module never heard from, once the start-up grace is over (not latched).
    pub fn wheel_missing(&self) -> Option<WheelFault> {
        self.missing
    }

    /// The latched wheel fault, if any.
    pub fn wheel_fault(&self) -> Option<WheelFault> {
        self.wheel_fault
    }

    /// A command that passed the receive checks, received at `rx_ns` (node clock). Ignored
    /// while the e-stop or a wheel fault is latched, and if stamped no later than the last
    /// reset.
    pub fn on_cmd(&mut self, cmd: &CmdVel, rx_ns: u64) {
        if self.estop_latched {
            self.counters.incr("cmd_vel.ignored_estop");
            return;
        }
        if self.wheels_held() {
            self.counters.incr("cmd_vel.ignored_wheel_fault");
            return;
        }
        if !self.every_wheel_heard() {
            self.counters.incr(IGNORED_WHEELS_UNHEARD);
            return;
        }
        if self
            .reset_stamp_ns
            .is_some_and(|r| cmd.header.stamp_ns <= r)
        {
            self.counters.incr("cmd_vel.older_than_reset");
            return;
        }
        self.slots[source_index(cmd.source)] = Some(Slot {
            twist: Twist2::new(cmd.x_mps, cmd.y_mps, cmd.yaw_radps),
            t_ref_ns: rx_ns.min(cmd.header.stamp_ns),
        });
    }

    /// An e-stop message (engage: obeyed even if late; reset: the caller checks freshness).
    pub fn on_estop(&mut self, e: &EStop) {
        match e.action {
            EStopAction::Engage => {
                if !self.estop_latched {
                    self.counters.incr("estop.engaged");
                }
                self.estop_latched = true;
                self.controller.estop();
                self.ramp = None;
                self.slots = [None; 4];
            }
            EStopAction::Reset => {
                if self.estop_latched {
                    self.counters.incr("estop.resets");
                }
                if self.wheel_fault.is_some() {
                    let now = self.last_step_ns.unwrap_or(0);
                    if self.unavailable_wheel(now).is_some() {
                        self.counters.incr(WHEEL_FAULT_RESET_REFUSED);
                    } else {
                        self.wheel_fault = None;
                    }
                }
                // A module in a fault of its own: the operator's reset acknowledges it. The
                // module is sent `ResetFault` + `Start` and must then confirm it is healthy
                // before anything is driven (`supervise_wheels`).
                if self.wheel_fault.is_none() {
                    for i in 0..WHEEL_COUNT {
                        if self.module_fault[i].is_some() && self.module_reset[i].is_none() {
                            self.module_reset[i] = Some(self.heartbeats[i]);
                            self.send_module_reset[i] = true;
                            self.counters.incr(MODULE_FAULT_RESETS);
                        }
                    }
                }
                self.estop_latched = false;
                self.controller.release_estop();
                self.slots = [None; 4];
                self.reset_stamp_ns = Some(e.header.stamp_ns);
            }
        }
    }

    /// A frame from the bus: wheel feedback is used, everything else ignored; undecodable
    /// frames counted.
    pub fn on_can_frame(&mut self, frame: &CanFrame) {
        self.counters.incr(names::CAN_RX_FRAMES);
        match decode_any(frame) {
            Ok(AnyFrame::WheelFeedback(node, fb)) => {
                if let Some(i) = self.wheel_nodes.iter().position(|n| *n == node) {
                    self.feedback[i] = Some(fb);
                    self.feedback_new[i] = true;
                    self.heard[i] = true;
                }
            }
            Ok(AnyFrame::Heartbeat(node, hb)) => {
                if let Some(i) = self.wheel_nodes.iter().position(|n| *n == node) {
                    self.heard[i] = true;
                    self.heartbeats[i] = self.heartbeats[i].wrapping_add(1);
                    let host_caused =
                        matches!(hb.fault, FaultCode::CommandTimeout | FaultCode::HostSilent);
                    self.host_fault[i] = hb.state == NodeState::Fault && host_caused;
                    self.module_fault[i] =
                        (hb.state == NodeState::Fault && !host_caused).then_some(hb.fault);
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
            self.pending_bus_off = true;
        }
    }

    /// Whether every wheel module has been heard from at least once.
    fn every_wheel_heard(&self) -> bool {
        self.last_heard_ns
            .iter()
            .zip(&self.heard)
            .all(|(t, heard)| t.is_some() || *heard)
    }

    /// The first watched wheel module (heard before) silent for longer than the timeout at
    /// `now_ns`.
    fn unavailable_wheel(&self, now_ns: u64) -> Option<WheelFault> {
        let timeout = self.config.wheel_timeout_ns;
        self.last_heard_ns
            .iter()
            .zip(self.wheel_nodes)
            .find_map(|(t, node)| {
                let silent_ns = now_ns.saturating_sub((*t)?);
                (silent_ns > timeout).then_some(WheelFault::Silent { node, silent_ns })
            })
    }

    /// The first wheel module never heard, once the timeout since the first step is over.
    /// The first module in a fault of its own that is not awaiting a reset's confirmation.
    fn module_in_fault(&self) -> Option<WheelFault> {
        (0..WHEEL_COUNT).find_map(|i| {
            let fault = self.module_fault[i].filter(|_| self.module_reset[i].is_none())?;
            Some(WheelFault::Module {
                node: self.wheel_nodes[i],
                fault,
            })
        })
    }

    /// No wheel may be driven: a wheel fault is latched, or a reset module has not yet
    /// confirmed it is healthy.
    fn wheels_held(&self) -> bool {
        self.wheel_fault.is_some() || self.module_reset.iter().any(Option::is_some)
    }

    fn missing_wheel(&self, now_ns: u64) -> Option<WheelFault> {
        let start = self.start_ns?;
        if now_ns.saturating_sub(start) <= self.config.wheel_timeout_ns {
            return None;
        }
        self.last_heard_ns
            .iter()
            .zip(self.wheel_nodes)
            .find_map(|(t, node)| t.is_none().then_some(WheelFault::Missing { node }))
    }

    /// Updates the wheels' last-heard times, reports a missing module and latches a wheel
    /// fault when one is due; returns the newly latched (or newly missing) fault.
    fn supervise_wheels(&mut self, now_ns: u64) -> Option<WheelFault> {
        for (t, heard) in self.last_heard_ns.iter_mut().zip(&mut self.heard) {
            if std::mem::take(heard) {
                *t = Some(now_ns);
            }
        }
        let missing = self.missing_wheel(now_ns);
        let newly_missing = missing.filter(|m| self.missing != Some(*m));
        self.missing = missing;
        if newly_missing.is_some() {
            self.counters.incr(WHEEL_MISSING);
        }
        for i in 0..WHEEL_COUNT {
            if let Some(at) = self.module_reset[i]
                && self.heartbeats[i].wrapping_sub(at) >= 2
            {
                // Confirmed healthy, or still in fault: then it latches again below.
                self.module_reset[i] = None;
                if self.module_fault[i].is_some() {
                    self.counters.incr(WHEEL_FAULT_RESET_REFUSED);
                }
            }
        }
        let fault = if std::mem::take(&mut self.pending_bus_off) {
            Some(WheelFault::BusOff)
        } else {
            self.unavailable_wheel(now_ns)
                .or_else(|| self.module_in_fault())
        };
        let Some(fault) = fault.filter(|_| self.wheel_fault.is_none()) else {
            return newly_missing;
        };
        if let WheelFault::Silent { .. } = fault {
            self.counters.incr(names::CAN_DEVICE_SILENT);
        }
        self.counters.incr(WHEEL_FAULTS);
        self.wheel_fault = Some(fault);
        self.slots = [None; 4];
        self.ramp = None;
        Some(fault)
    }

    /// The step time went backward (the nodes' clocks never do; defence in depth):
    /// every command's age is unknown, so every slot is cleared, and the wheels are stopped
    /// at once (a ramp counted in the old time base could not be trusted to end).
    fn clock_went_backward(&mut self) {
        self.counters.incr(CLOCK_BACKWARD);
        self.forget_commands_and_stop();
    }

    /// Clears every command slot and any ramp, and stops the wheels at once (the
    /// controller's e-stop, released again unless the e-stop is latched): what a step does
    /// when its commands' ages cannot be trusted.
    fn forget_commands_and_stop(&mut self) {
        self.slots = [None; 4];
        self.ramp = None;
        self.controller.estop();
        if !self.estop_latched {
            self.controller.release_estop();
        }
    }

    fn live_source(&self, now_ns: u64) -> Option<(CmdSource, Twist2)> {
        CmdSource::ALL
            .iter()
            .filter_map(|s| {
                let slot = self.slots[source_index(*s)]?;
                let timeout = self.config.source_timeout_ns[source_index(*s)];
                (now_ns.saturating_sub(slot.t_ref_ns) <= timeout).then_some((*s, slot.twist))
            })
            .max_by_key(|(s, _)| s.priority())
    }

    /// The base's own previous step was longer ago than `wheel_timeout`: the base itself
    /// was absent (a frozen or starved process), not commanding the modules, whose silence
    /// meanwhile is its own doing, not theirs. Its commands are as old as the gap, and the
    /// modules have stopped on their own host-silence timeout: the wheels are stopped at
    /// once (as after a backward clock), and supervision starts again as at start-up: no
    /// command is obeyed until every module has been heard anew, and one not heard within
    /// `wheel_timeout` is reported `Missing`. A latched fault or e-stop stays latched.
    fn own_stall(&mut self, now_ns: u64) {
        self.counters.incr(OWN_STALL);
        self.forget_commands_and_stop();
        self.last_heard_ns = [None; WHEEL_COUNT];
        self.feedback_at_ns = [None; WHEEL_COUNT];
        self.start_ns = Some(now_ns);
    }

    /// The time since the previous step when a step at `now_ns` would find the base stalled
    /// (longer than `wheel_timeout`; [`step`](Self::step) then restarts supervision).
    pub fn stalled_for_ns(&self, now_ns: u64) -> Option<u64> {
        let gap = now_ns.saturating_sub(self.last_step_ns?);
        (gap > self.config.wheel_timeout_ns).then_some(gap)
    }

    /// One control step at `now_ns`.
    pub fn step(&mut self, now_ns: u64) -> BaseOutput {
        let mut out = BaseOutput {
            commands: self.last_sent,
            frames: Vec::new(),
            mode: self.mode,
            active_source: None,
            watchdog_stopping: false,
            refused: false,
            new_wheel_fault: None,
        };
        self.step_into(now_ns, &mut out);
        out
    }

    /// [`BaseCore::step`] into `out` (every field overwritten, its frame buffer cleared and
    /// reused): what the node and the simulator call every step, allocating nothing in
    /// steady state.
    pub fn step_into(&mut self, now_ns: u64, result: &mut BaseOutput) {
        let mut frames = std::mem::take(&mut result.frames);
        frames.clear();
        if self.last_step_ns.is_some_and(|t| now_ns < t) {
            self.clock_went_backward();
        } else if self.stalled_for_ns(now_ns).is_some() {
            self.own_stall(now_ns);
        }
        let dt_s = match self.last_step_ns {
            Some(t) => (now_ns.saturating_sub(t) as f64 * 1e-9).min(0.1),
            None => self.config.period_ns as f64 * 1e-9,
        };
        self.last_step_ns = Some(now_ns);
        self.start_ns.get_or_insert(now_ns);
        self.update_odometry(now_ns);
        self.sync_headings();
        let new_wheel_fault = self.supervise_wheels(now_ns);

        let live = if self.estop_latched || self.wheels_held() {
            None
        } else {
            self.live_source(now_ns)
        };
        if self.was_live && live.is_none() && !self.estop_latched && !self.wheels_held() {
            self.counters.incr(names::WATCHDOG_TRIPS);
            if self.controller.drive_mps().iter().any(|u| *u != 0.0) {
                self.ramp = Some(StopRamp {
                    start_ns: now_ns,
                    drive0_mps: *self.controller.drive_mps(),
                    steer_rad: *self.controller.steer_rad(),
                });
            }
        }
        self.was_live = live.is_some();

        let mut watchdog_stopping = false;
        let (steer, drive, mode, active) = if self.wheels_held() {
            // Zero speed on every wheel now, headings held; the controller's speeds zeroed so
            // that motion after a reset starts from rest.
            let steer = *self.controller.steer_rad();
            self.controller.estop();
            if !self.estop_latched {
                self.controller.release_estop();
            }
            let mode = if self.estop_latched {
                SteeringMode::EStopped
            } else {
                SteeringMode::Stopped
            };
            (steer, [0.0; WHEEL_COUNT], mode, None)
        } else if let Some(ramp) = self.ramp {
            // The stop completes before anything else is obeyed.
            watchdog_stopping = true;
            let elapsed = now_ns.saturating_sub(ramp.start_ns) + self.config.period_ns;
            let k = 1.0 - elapsed as f64 / self.config.stop_ramp_ns as f64;
            if k <= 0.0 {
                self.ramp = None;
                // Zero the controller's speeds, keep its headings and counters.
                self.controller.estop();
                self.controller.release_estop();
                (
                    ramp.steer_rad,
                    [0.0; WHEEL_COUNT],
                    SteeringMode::Stopped,
                    None,
                )
            } else {
                (
                    ramp.steer_rad,
                    ramp.drive0_mps.map(|u| u * k),
                    SteeringMode::Decelerating,
                    None,
                )
            }
        } else {
            let cmd = match live {
                Some((_, twist)) => self.config.limits.apply_command(twist).0,
                None => Twist2::ZERO,
            };
            if live.is_some() {
                self.ever_commanded = true;
            }
            let out = self.controller.step(&cmd, dt_s);
            let mode = if self.estop_latched {
                SteeringMode::EStopped
            } else {
                mode_of(out.state)
            };
            (
                out.wheels.map(|w| w.steer_rad),
                out.wheels.map(|w| w.drive_mps),
                mode,
                live.map(|(s, _)| s),
            )
        };
        self.active = active;
        self.mode = mode;

        let commands: [WheelCommand; WHEEL_COUNT] = std::array::from_fn(|i| WheelCommand {
            steer_rad: steer[i],
            drive_mps: if self.estop_latched { 0.0 } else { drive[i] },
            enable: !self.estop_latched,
        });
        let (commands, refused) = self.checked_frames(commands, &mut frames);
        if !self.estop_latched && self.wheel_fault.is_none() {
            for i in 0..WHEEL_COUNT {
                let due = self.last_reset_ns[i]
                    .is_none_or(|t| now_ns.saturating_sub(t) >= RESET_INTERVAL_NS);
                if self.host_fault[i] && due {
                    self.host_fault[i] = false;
                    self.last_reset_ns[i] = Some(now_ns);
                    self.counters.incr(WHEEL_FAULT_RESETS);
                    frames.extend(reset_and_start(self.wheel_nodes[i]));
                }
            }
        }
        for i in 0..WHEEL_COUNT {
            if std::mem::take(&mut self.send_module_reset[i]) {
                frames.extend(reset_and_start(self.wheel_nodes[i]));
            }
        }
        if now_ns >= self.next_heartbeat_ns {
            self.next_heartbeat_ns = now_ns + (1e9 / HEARTBEAT_RATE_HZ) as u64;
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
            if let Ok(f) = hb.encode(BASE_HOST) {
                frames.push(f);
            }
        }
        self.counters.add(names::CAN_TX_FRAMES, frames.len() as u64);
        *result = BaseOutput {
            commands,
            frames,
            mode,
            active_source: active,
            watchdog_stopping,
            refused,
            new_wheel_fault,
        };
    }

    /// The stop batch sent at shutdown: zero speed, headings held, power stages disabled.
    pub fn shutdown_frames(&mut self) -> Vec<CanFrame> {
        self.controller.estop();
        self.ramp = None;
        let cmds = self.last_sent.map(|c| WheelCommand {
            steer_rad: c.steer_rad,
            drive_mps: 0.0,
            enable: false,
        });
        let mut frames = Vec::with_capacity(WHEEL_COUNT);
        self.checked_frames(cmds, &mut frames);
        frames
    }

    /// Checks and encodes `commands`; on any refusal, a stop at the last sent headings.
    /// Appends the frames to `frames`; returns the commands sent and whether they were the
    /// stop.
    fn checked_frames(
        &mut self,
        commands: [WheelCommand; WHEEL_COUNT],
        frames: &mut Vec<CanFrame>,
    ) -> ([WheelCommand; WHEEL_COUNT], bool) {
        if self.encode_all(&commands, frames) {
            self.last_sent = commands;
            return (commands, false);
        }
        self.counters.incr(names::CAN_TX_REFUSED);
        let stop = self.last_sent.map(|c| WheelCommand {
            steer_rad: c.steer_rad,
            drive_mps: 0.0,
            enable: c.enable && !self.estop_latched,
        });
        // The last sent headings were encoded once, so this cannot fail; if it ever did,
        // send the power-stage-off stop at heading 0.
        if !self.encode_all(&stop, frames) {
            let off = WheelCommand::default();
            frames.extend(self.wheel_nodes.iter().filter_map(|n| off.encode(*n).ok()));
        }
        self.controller.estop();
        if !self.estop_latched {
            self.controller.release_estop();
        }
        self.ramp = None;
        (stop, true)
    }

    /// Appends every command's frame to `frames`, or none (false) if any is out of range or
    /// refused by its encoder.
    fn encode_all(
        &self,
        commands: &[WheelCommand; WHEEL_COUNT],
        frames: &mut Vec<CanFrame>,
    ) -> bool {
        let wheels = self.geometry.wheels();
        let start = frames.len();
        for ((c, w), node) in commands.iter().zip(wheels).zip(self.wheel_nodes) {
            let ok = c.steer_rad.is_finite()
                && c.drive_mps.is_finite()
                && w.in_range(c.steer_rad)
                && c.drive_mps.abs() <= w.max_drive_speed_mps;
            match c.encode(node) {
                Ok(f) if ok => frames.push(f),
                _ => {
                    frames.truncate(start);
                    return false;
                }
            }
        }
        true
    }

    /// Integrates the odometry over the time since its last integration, from fresh
    /// feedback only (see the module docs).
    fn update_odometry(&mut self, now_ns: u64) {
        for (at, new) in self.feedback_at_ns.iter_mut().zip(&mut self.feedback_new) {
            if std::mem::take(new) {
                *at = Some(now_ns);
            }
        }
        let Some(fb) = self.full_feedback() else {
            self.odometry_status = msg::OdometryStatus::NoFeedback;
            return;
        };
        let max_age = self.config.odometry_max_age_ns;
        let fresh = self
            .feedback_at_ns
            .iter()
            .all(|t| t.is_some_and(|t| now_ns.saturating_sub(t) <= max_age));
        if !fresh {
            self.counters.incr(ODOMETRY_STALE_STEPS);
            self.odometry_status = msg::OdometryStatus::Stale;
            self.odometry_last_ns = None;
            self.twist = Twist2::ZERO;
            return;
        }
        let dt_s = self
            .odometry_last_ns
            .map_or(0.0, |t| (now_ns.saturating_sub(t) as f64 * 1e-9).min(0.1));
        self.odometry_last_ns = Some(now_ns);
        let fb = fb.map(|f| OdomFeedback::new(f.steer_rad, f.drive_mps));
        if let Some(u) = self.odometry.update(&self.geometry, &fb, dt_s) {
            self.twist = u.estimate.twist;
            self.odometry_status = msg::OdometryStatus::Tracking;
        } else {
            self.odometry_status = msg::OdometryStatus::Stale;
            self.twist = Twist2::ZERO;
        }
    }

    fn full_feedback(&self) -> Option<[WheelFeedback; WHEEL_COUNT]> {
        let mut out = [WheelFeedback::default(); WHEEL_COUNT];
        for (o, f) in out.iter_mut().zip(&self.feedback) {
            *o = (*f)?;
        }
        Some(out)
    }

    /// Before any command was obeyed, adopt the measured headings so the first output does
    /// not swing the wheels.
    fn sync_headings(&mut self) {
        if self.headings_synced || self.ever_commanded || self.ramp.is_some() {
            return;
        }
        let Some(fb) = self.full_feedback() else {
            return;
        };
        let wheels = self.geometry.wheels();
        let steer = std::array::from_fn(|i| wheels[i].clamp_steer(fb[i].steer_rad));
        if let Ok(mut c) =
            SteeringController::with_headings(self.geometry.clone(), self.config.steering, steer)
        {
            if self.estop_latched {
                c.estop();
            }
            self.controller = c;
            self.headings_synced = true;
        }
    }

    /// The base state now (header to be stamped by the publisher).
    pub fn state(&self) -> msg::BaseState {
        let pose = self.odometry.odom_from_base();
        let clamp = |v: f64, r: handguide_protocol::validate::Range| {
            if v.is_finite() {
                v.clamp(r.min, r.max)
            } else {
                0.0
            }
        };
        use handguide_protocol::msg::bounds as b;
        let wheels = (0..WHEEL_COUNT)
            .map(|i| {
                let cmd = self.last_sent[i];
                let (steer, speed) =
                    self.feedback[i].map_or((cmd.steer_rad, 0.0), |f| (f.steer_rad, f.drive_mps));
                msg::WheelState {
                    steer_rad: clamp(steer, b::ANGLE_RAD),
                    speed_mps: clamp(speed, b::LINEAR_SPEED_MPS),
                    steer_cmd_rad: clamp(cmd.steer_rad, b::ANGLE_RAD),
                    speed_cmd_mps: clamp(cmd.drive_mps, b::LINEAR_SPEED_MPS),
                }
            })
            .collect();
        msg::BaseState {
            header: Header::new(
                NodeName::new("base").unwrap_or_else(|_| unreachable!("valid name")),
                0,
                0,
            ),
            pose: msg::Pose2 {
                x_m: clamp(pose.x_m, b::WORLD_POSITION_M),
                y_m: clamp(pose.y_m, b::WORLD_POSITION_M),
                yaw_rad: clamp(pose.yaw_rad, b::HEADING_RAD),
            },
            twist: msg::Twist2 {
                x_mps: clamp(self.twist.x_mps, b::LINEAR_SPEED_MPS),
                y_mps: clamp(self.twist.y_mps, b::LINEAR_SPEED_MPS),
                yaw_radps: clamp(self.twist.yaw_radps, b::YAW_RATE_RADPS),
            },
            wheels,
            mode: self.mode,
            reorientation_count: u32::try_from(self.controller.reorientation_stops())
                .unwrap_or(u32::MAX),
            active_source: self.active,
            estop_latched: self.estop_latched,
            odometry: Some(self.odometry_status),
            wheel_fault: self.wheel_fault.or(self.missing).map(|f| f.report()),
        }
    }

    /// Reorientation stops since start.
    pub fn reorientation_stops(&self) -> u64 {
        self.controller.reorientation_stops()
    }
}

fn mode_of(s: SteeringState) -> SteeringMode {
    match s {
        SteeringState::Driving => SteeringMode::Driving,
        SteeringState::Decelerating => SteeringMode::Decelerating,
        SteeringState::Reorienting => SteeringMode::Reorienting,
        SteeringState::Stopped => SteeringMode::Stopped,
        SteeringState::EStopped => SteeringMode::EStopped,
    }
}

/// The base's run-time parameters (`<ns>/param/base`, docs/NODES.md). Limits may be lowered
/// and raised back up to the ones the node started with (its config, itself within the
/// robot description), never above; `0` turns the optional limits off. A change applies
/// at the next step. Every change goes through [`BaseCoreConfig::validate`] or the steering
/// controller's own validation, so no value that would break a safety bound is taken.
const BASE_PARAMS: [&str; 9] = [
    "limits.max_linear_mps",
    "limits.max_angular_radps",
    "limits.icr_zone_ratio",
    "limits.min_turning_radius_m",
    "watchdog_ms",
    "steering.reorientation_threshold_rad",
    "steering.slow_until_aligned_rad",
    "steering.hold_headings_at_zero_speed",
    "steering.compensate_steer_rate",
];

impl Params for BaseCore {
    fn param_names(&self) -> Vec<String> {
        BASE_PARAMS.iter().map(|s| (*s).to_owned()).collect()
    }

    fn get_param(&self, name: &str) -> Option<ParamValue> {
        let l = &self.config.limits;
        let st = self.controller.config();
        let f = ParamValue::F64;
        Some(match name {
            "limits.max_linear_mps" => f(l.max_linear_mps),
            "limits.max_angular_radps" => f(l.max_angular_radps),
            "limits.icr_zone_ratio" => f(l.icr_zone_ratio.unwrap_or(0.0)),
            "limits.min_turning_radius_m" => f(l.min_turning_radius_m.unwrap_or(0.0)),
            "watchdog_ms" => f(self.config.watchdog_ns as f64 / MS as f64),
            "steering.reorientation_threshold_rad" => f(st.reorientation_threshold_rad),
            "steering.slow_until_aligned_rad" => f(st.slow_until_aligned_rad.unwrap_or(0.0)),
            "steering.hold_headings_at_zero_speed" => {
                ParamValue::Bool(st.hold_headings_at_zero_speed)
            }
            "steering.compensate_steer_rate" => ParamValue::Bool(st.compensate_steer_rate),
            _ => return None,
        })
    }

    fn set_param(&mut self, name: &str, value: &ParamValue) -> Result<(), ParamError> {
        let mut c = self.config.clone();
        let mut st = *self.controller.config();
        let top = self.ceiling;
        match name {
            "limits.max_linear_mps" => {
                c.limits.max_linear_mps =
                    check_range(name, as_f64(name, value)?, 0.01, top.max_linear_mps)?
            }
            "limits.max_angular_radps" => {
                c.limits.max_angular_radps =
                    check_range(name, as_f64(name, value)?, 0.01, top.max_angular_radps)?
            }
            "limits.icr_zone_ratio" => {
                let r = check_range(name, as_f64(name, value)?, 0.0, 0.99)?;
                c.limits.icr_zone_ratio = (r > 0.0).then_some(r);
            }
            "limits.min_turning_radius_m" => {
                let r = check_range(name, as_f64(name, value)?, 0.0, 10.0)?;
                c.limits.min_turning_radius_m = (r > 0.0).then_some(r);
            }
            "watchdog_ms" => {
                let ms = check_range(name, as_f64(name, value)?, 1.0, 200.0)?;
                let ns = (ms * MS as f64).round() as u64;
                // Each source's timeout stays within the watchdog.
                for t in &mut c.source_timeout_ns {
                    *t = (*t).min(ns);
                }
                c.watchdog_ns = ns;
            }
            "steering.reorientation_threshold_rad" => {
                st.reorientation_threshold_rad = as_f64(name, value)?
            }
            "steering.slow_until_aligned_rad" => {
                let e0 = as_f64(name, value)?;
                st.slow_until_aligned_rad = (e0 != 0.0).then_some(e0);
            }
            "steering.hold_headings_at_zero_speed" => {
                st.hold_headings_at_zero_speed = as_bool(name, value)?
            }
            "steering.compensate_steer_rate" => st.compensate_steer_rate = as_bool(name, value)?,
            _ => return Err(ParamError::Unknown(name.to_owned())),
        }
        c.steering = st;
        c.validate()
            .map_err(|e| ParamError::Refused(e.to_string()))?;
        self.controller
            .set_config(st)
            .map_err(|e| ParamError::Refused(e.to_string()))?;
        self.config = c;
        Ok(())
    }
}

#[cfg(test)]
mod tests;

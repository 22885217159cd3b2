//! Emulators of IRL-1's CAN controller modules: one [`JointModuleEmulator`] per arm joint,
//! one [`WheelModuleEmulator`] per wheel, built and wired to a [`CanBus`] by [`DeviceSet`].
//! The host side of the supervision, [`HostMonitor`] (which devices have fallen silent), is
//! the nodes' own (`handguide_cores::supervision`), re-exported here for the device tests.
//!
//! They speak the frame layouts of `handguide_protocol::can` exactly as the real modules
//! would, so the hosts' CAN code runs against them unchanged. Pure and deterministic: time
//! is passed in as nanoseconds, nothing reads a clock.
//!
//! # Wiring to the physics
//!
//! The emulators do not know the plants. Each physics step the runner reads
//! [`JointModuleEmulator::actuator_command`] (a [`JointActuation`]: the torque the module's
//! power stage applies) and [`WheelModuleEmulator::setpoint`] (a [`WheelActuation`]: the steer
//! angle and contact-point speed the module servoes to; the plant applies the wheel's rate
//! and acceleration limits), and feeds the measurements back with `update_sensors`
//! ([`JointSensors`], [`WheelSensors`]). [`DeviceSet`] has per-arm and all-wheel versions of
//! both. Calling [`DeviceSet::step`] at the physics rate (or at least at every
//! [`DeviceSet::next_due_ns`]) keeps the feedback on its schedule and the timeouts exact.
//!
//! # Module behaviour
//!
//! State machine ([`NodeState`]), shared by both kinds:
//!
//! | from | event | to |
//! |---|---|---|
//! | `Boot` | first valid command for this node, or first heartbeat of its host | `Operational` |
//! | `Boot`, `Stopped` | `NodeCommand` start | `Operational` |
//! | any but `Fault` | `NodeCommand` stop (the e-stop) | `Stopped` |
//! | `Operational` | no valid command for [`ModuleTiming::command_timeout_ns`] | `Fault` (`CommandTimeout`) |
//! | any but `Fault` | host heartbeat silent for [`ModuleTiming::host_timeout_ns`] | `Fault` (`HostSilent`) |
//! | any but `Fault` | own controller bus-off, non-finite sensor, injected fault | `Fault` (`BusError`, `EncoderError`, ...) |
//! | `Fault` | `NodeCommand` reset fault | `Stopped` |
//!
//! The first fault is kept (it is the cause); later ones do not overwrite it. Only
//! `Operational` with an enabled command drives the actuator; every other case is the safe
//! state. Leaving `Fault` always takes an explicit reset **and** start: commands that resume
//! after a timeout are counted in [`ModuleCounters::rx_ignored`] and do nothing, so a host
//! that comes back must re-enable deliberately (docs/DESIGN.md §9: a node comes back stopped). The
//! command watchdog is armed by the first command after entering `Operational` (a host's
//! heartbeat may precede its first command by a heartbeat period).
//!
//! Frames: every frame addressed to the module's node id (and the broadcast `0x000`) is
//! checked in full. Undecodable ones (wrong length, reserved bits or value, unknown code or
//! function, an id of ours with a function we never receive) count in
//! [`ModuleCounters::rx_invalid`]; decodable ones outside the module's own limits (a torque
//! above the joint's maximum, a steer angle beyond the chassis stops, a drive speed above the
//! wheel's maximum, a spring reference outside the joint range) count in
//! [`ModuleCounters::rx_out_of_range`]. Neither is acted on, neither is clamped, and
//! neither refreshes the command watchdog: only a valid command counts as one.
//!
//! # Timeout choices
//!
//! * Command timeout **50 ms** (both kinds, [`DEFAULT_COMMAND_TIMEOUT_NS`]): ten exchange
//!   periods at 200 Hz, so a few lost or retransmitted frames never trip it, and it leaves
//!   150 ms of docs/DESIGN.md §9's 200 ms "zero wheel speed commanded" budget to the hosts' own
//!   watchdogs. A wheel module then commands zero drive speed and holds its steering at the
//!   measured angle it had when it stopped following commands (the headings are kept, and a
//!   stopped base never starts steering on its own).
//! * A joint's safe state is a **passive damping brake** `τ = −b q̇` (what a motor driver
//!   does by shorting the windings), not zero torque: IRL-1's arms carry their own weight at
//!   the shoulders, and with zero torque a timed-out arm would fall freely onto whatever is
//!   under it; the brake lets it sink slowly and can never inject energy (`τ q̇ ≤ 0`), so it
//!   cannot cause motion. `b` defaults to the joint's maximum torque over
//!   [`DEFAULT_BRAKE_FULL_TORQUE_RADPS`] = 2 rad/s (10 N·m·s/rad for the 20 N·m shoulder
//!   joints: the ~6 N·m of gravity on a shoulder tilt sinks it at ~0.6 rad/s).
//!   [`JointSafeState::ZeroTorque`] is the other choice. The brake is computed from the
//!   latest measured velocity and also reported as [`JointMode::Brake`] with its `b`, so a
//!   plant may integrate it implicitly (an explicit `−b q̇` of the previous step is stable
//!   only while `b·dt < 2 I` for the joint's inertia `I`).
//! * Host silence: a device whose host's heartbeat stops for 300 ms (three heartbeats,
//!   `HEARTBEAT_TIMEOUT_NS`) faults with `HostSilent`; the host side detects a silent device
//!   the same way with [`HostMonitor`], so a silent node is seen from both sides.
//!
//! There is no `HostTimeout` code in the protocol's [`FaultCode`]: a command timeout is
//! reported as [`FaultCode::CommandTimeout`] (and the `command_timeout` status bit of the
//! feedback), host heartbeat silence as [`FaultCode::HostSilent`].
//!
//! [`CanBus`]: crate::canbus::CanBus
//! [`NodeState`]: handguide_protocol::can::NodeState
//! [`FaultCode`]: handguide_protocol::can::FaultCode
//! [`FaultCode::CommandTimeout`]: handguide_protocol::can::FaultCode::CommandTimeout
//! [`FaultCode::HostSilent`]: handguide_protocol::can::FaultCode::HostSilent

mod common;
mod joint;
mod set;
mod wheel;

#[cfg(test)]
mod tests;

use handguide_protocol::can::heartbeat::HEARTBEAT_TIMEOUT_NS;
use handguide_protocol::can::{CanFrame, FaultCode, NodeId, NodeState};

pub use handguide_cores::supervision::{
    DeviceHealth, HUNG_AFTER_REPEATS, HostMonitor, MonitorEvent,
};
pub use joint::{
    JointActuation, JointMode, JointModuleConfig, JointModuleEmulator, JointSafeState, JointSensors,
};
pub use set::{DeviceError, DeviceSet, DeviceSetConfig, step_device};
pub use wheel::{WheelActuation, WheelModuleConfig, WheelModuleEmulator, WheelSensors};

/// The set of emulators on one bus, under the name the simulator issue uses.
pub type CanDevices = DeviceSet;

/// Default feedback period: the 200 Hz exchange of `can::schedule`, ns.
pub const DEFAULT_FEEDBACK_PERIOD_NS: u64 = 5_000_000;
/// Default heartbeat period (10 Hz), ns.
pub const DEFAULT_HEARTBEAT_PERIOD_NS: u64 = 100_000_000;
/// Default command timeout, ns (see the module docs).
pub const DEFAULT_COMMAND_TIMEOUT_NS: u64 = 50_000_000;
/// Speed at which the default joint brake reaches the joint's torque limit, rad/s.
pub const DEFAULT_BRAKE_FULL_TORQUE_RADPS: f64 = 2.0;
/// Most overdue feedback frames a module sends in one poll (when stepped too coarsely);
/// older ones are skipped and counted.
pub const MAX_FEEDBACK_CATCH_UP: u32 = 4;

/// When a module talks and how long it waits for its host.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModuleTiming {
    /// Period of the feedback frame, ns (0 = no feedback).
    pub feedback_period_ns: u64,
    /// Period of the heartbeat, ns (0 = no heartbeat).
    pub heartbeat_period_ns: u64,
    /// Longest gap between valid commands while operational, ns.
    pub command_timeout_ns: u64,
    /// Longest silence of the host's heartbeat once it has been heard, ns; `None` disables
    /// the check.
    pub host_timeout_ns: Option<u64>,
    /// Delay of the first feedback and heartbeat after the module's first poll, ns (to
    /// stagger modules; 0 by default).
    pub phase_ns: u64,
}

impl Default for ModuleTiming {
    fn default() -> Self {
        ModuleTiming {
            feedback_period_ns: DEFAULT_FEEDBACK_PERIOD_NS,
            heartbeat_period_ns: DEFAULT_HEARTBEAT_PERIOD_NS,
            command_timeout_ns: DEFAULT_COMMAND_TIMEOUT_NS,
            host_timeout_ns: Some(HEARTBEAT_TIMEOUT_NS),
            phase_ns: 0,
        }
    }
}

/// What a module received, refused and sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ModuleCounters {
    /// Frames delivered to the module by the bus (everything on the bus but its own).
    pub frames_seen: u64,
    /// Valid commands applied (they refreshed the command watchdog).
    pub commands_applied: u64,
    /// Valid gains frames applied (joints only).
    pub gains_applied: u64,
    /// Node commands that applied to this module.
    pub node_commands: u64,
    /// Undecodable frames addressed to this module (or broadcast), ignored.
    pub rx_invalid: u64,
    /// Decodable frames with values outside the module's limits, ignored.
    pub rx_out_of_range: u64,
    /// Valid commands refused because the module is stopped or in fault.
    pub rx_ignored: u64,
    /// Feedback frames handed to the bus.
    pub feedback_sent: u64,
    /// Heartbeats handed to the bus.
    pub heartbeats_sent: u64,
    /// Overdue feedback frames skipped (the module was polled too rarely).
    pub feedback_skipped: u64,
    /// Feedback frames not sent because a measured value does not fit its field.
    pub tx_encode_errors: u64,
    /// Frames the bus refused (bus-off, full queue).
    pub tx_refused: u64,
    /// Entries into `Fault`.
    pub faults: u64,
}

/// What [`DeviceSet`] needs of an emulator: the CAN side of a module.
pub trait CanDevice {
    /// The module's node id.
    fn node(&self) -> NodeId;
    /// Handles one frame the bus delivered at `at_ns` (its end on the wire).
    fn receive(&mut self, frame: &CanFrame, at_ns: u64);
    /// Runs the module's clocks up to `now_ns` and appends the frames due by then, each
    /// with the instant it was due.
    fn poll(&mut self, now_ns: u64, out: &mut Vec<(u64, CanFrame)>);
    /// The earliest instant something is due (a frame or a timeout), if anything is.
    fn next_due_ns(&self) -> Option<u64>;
    /// Enters `Fault` with `code` (ignored for [`FaultCode::None`] or when already in fault).
    fn inject_fault(&mut self, code: FaultCode);
    /// Notes that the bus refused a frame the module handed it.
    fn tx_refused(&mut self);
    /// The module's state.
    fn state(&self) -> NodeState;
    /// The module's fault ([`FaultCode::None`] unless in fault).
    fn fault(&self) -> FaultCode;
    /// The module's counters.
    fn counters(&self) -> &ModuleCounters;
    /// Power cycle at `now_ns`: back to `Boot`, setpoints and gains cleared, counters kept.
    fn restart(&mut self, now_ns: u64);
}

//! The entity path layout: every path the visualiser writes, in one place (documented in
//! `docs/VISUALISATION.md`).
//!
//! ```text
//! world                         view coordinates (right-handed, Z up), static
//! ├── walls                     wall segments (boxes as their edges), static
//! ├── door                      the door opening (from the `door` pose), static
//! ├── regions/<name>            goal regions as outlines, static
//! ├── paths/<name>              guide paths (`paths/guide`), static
//! ├── poses                     named poses as labelled points, static
//! ├── trail                     where the base centre has been, sim_time
//! ├── guide                     the guiding person (simulator truth; monitor)
//! ├── clearance                 robot's nearest point ↔ nearest wall point, sim_time
//! ├── robot                     Transform3D world ← {B}, sim_time
//! │   ├── base                  footprint box, static; base/outline at floor level
//! │   ├── body                  mast from the base to the shoulders, static
//! │   ├── wheels/<name>         contact point; wheels/<name>/heading, wheels/<name>/drive,
//! │   │                         wheels/<name>/drive_cmd (commanded; monitor only)
//! │   ├── icr                   instantaneous centre of rotation; icr/rays to the wheels
//! │   ├── twist/requested       guidance output (arrow, planar linear part; runner)
//! │   ├── twist/<source>        a command source's cmd_vel: guide, teleop, nav, scripted
//! │   │                         (monitor)
//! │   ├── twist/executed        what the base controller executes (monitor: the twist of
//! │   │                         the wheel commands)
//! │   ├── twist/actual          the measured body twist
//! │   └── arms/<side>/links     shoulder → … → elbow → gripper; arms/<side>/gripper
//! └── forces/<side>/applied     true operator force at the gripper (world frame)
//!     forces/<side>/estimated   the arm's estimate of it
//!     forces/<side>/f_a, f_s    its components (monitor, from the arm wrench)
//! plots/...                     time series (Scalars), see the constants below
//! events                        TextLog: reorientation, collision, e-stop, watchdog, run,
//!                               node joined/lost, undecodable messages (monitor)
//! status/steering               TextDocument: the steering state, logged on change
//! status/base                   TextDocument: mode, active source, e-stop (monitor)
//! status/nodes                  TextDocument: the nodes alive (monitor)
//! status/summary                TextDocument: the run summary (JSON)
//! ```

use handguide_protocol::robot::ArmSide;

/// The timeline of simulated time since the start of a run, ns (the runner's only timeline;
/// the monitor's when it hears a simulator clock).
pub const SIM_TIME: &str = "sim_time";
/// rerun's wall-clock timeline, set on every row of a live (monitor) recording.
pub const LOG_TIME: &str = "log_time";

/// Root of the 3D scene.
pub const WORLD: &str = "world";
/// Wall segments.
pub const WALLS: &str = "world/walls";
/// The door opening.
pub const DOOR: &str = "world/door";
/// Parent of the region outlines.
pub const REGIONS: &str = "world/regions";
/// Parent of the named paths.
pub const PATHS: &str = "world/paths";
/// Named poses.
pub const POSES: &str = "world/poses";
/// The robot's nearest point to the nearest wall, joined to it (labelled with the distance).
pub const CLEARANCE: &str = "world/clearance";
/// The guiding person's position (simulator truth; monitor).
pub const GUIDE: &str = "world/guide";
/// Trail of the base centre.
pub const TRAIL: &str = "world/trail";
/// The robot's base frame `{B}` (its Transform3D is the base pose).
pub const ROBOT: &str = "world/robot";
/// Footprint box.
pub const BASE: &str = "world/robot/base";
/// Footprint outline on the floor.
pub const BASE_OUTLINE: &str = "world/robot/base/outline";
/// Mast and shoulder bar.
pub const BODY: &str = "world/robot/body";
/// Instantaneous centre of rotation of the executed command.
pub const ICR: &str = "world/robot/icr";
/// Lines from the ICR to each wheel contact.
pub const ICR_RAYS: &str = "world/robot/icr/rays";
/// Requested twist arrow.
pub const TWIST_REQUESTED: &str = "world/robot/twist/requested";
/// Executed twist arrow.
pub const TWIST_EXECUTED: &str = "world/robot/twist/executed";
/// Actual twist arrow.
pub const TWIST_ACTUAL: &str = "world/robot/twist/actual";

/// Text log of events.
pub const EVENTS: &str = "events";
/// Steering state as a text document.
pub const STATUS_STEERING: &str = "status/steering";
/// The run summary (JSON) as a text document.
pub const SUMMARY: &str = "status/summary";
/// The base's mode, active command source and e-stop as a text document (monitor).
pub const STATUS_BASE: &str = "status/base";
/// The nodes alive, from their liveliness tokens (monitor).
pub const STATUS_NODES: &str = "status/nodes";
/// E-stop latched (1) or not (0), from the base state (monitor).
pub const PLOT_ESTOP_LATCHED: &str = "plots/steering/estop_latched";
/// Number of nodes alive, from liveliness (monitor).
pub const PLOT_NODES_ALIVE: &str = "plots/monitor/nodes_alive";
/// Parent of the per-node diagnostics series: `plots/diag/<node>/<metric>`.
pub const PLOT_DIAG: &str = "plots/diag";
/// Parent of the monitor's own series: `plots/monitor/undecodable/<key>` (count per key).
pub const PLOT_MONITOR: &str = "plots/monitor";

/// Steering state as a number (see [`super::geometry::steering_state_code`]).
pub const PLOT_STEERING_STATE: &str = "plots/steering/state";
/// Reorientation stops so far.
pub const PLOT_REORIENTATION_STOPS: &str = "plots/steering/reorientation_stops";
/// Chassis clearance to the nearest wall.
pub const PLOT_CLEARANCE_FOOTPRINT: &str = "plots/clearance/footprint";
/// Clearance counting the arms.
pub const PLOT_CLEARANCE_ROBOT: &str = "plots/clearance/robot";
/// Operator progress (0..1).
pub const PLOT_OPERATOR_PROGRESS: &str = "plots/operator/progress";
/// Parent of the CAN bus load series (fraction 0..1), one child per reporting node.
pub const PLOT_CAN_BUS_LOAD: &str = "plots/can/bus_load";
/// Parent of the pipeline latency series (ms), one child per stage.
pub const PLOT_LATENCY: &str = "plots/latency";

/// The three twist components plotted, with their units.
pub const TWIST_AXES: [&str; 3] = ["x", "y", "yaw"];
/// The three twist sources plotted.
pub const TWIST_SOURCES: [&str; 3] = ["requested", "executed", "actual"];

/// `world/robot/wheels/<name>`: the contact point.
pub fn wheel(name: &str) -> String {
    format!("world/robot/wheels/{name}")
}

/// `world/robot/wheels/<name>/heading`: the wheel seen from above, along its rolling line.
pub fn wheel_heading(name: &str) -> String {
    format!("world/robot/wheels/{name}/heading")
}

/// `world/robot/wheels/<name>/drive`: drive speed along the rolling line.
pub fn wheel_drive(name: &str) -> String {
    format!("world/robot/wheels/{name}/drive")
}

/// `world/robot/wheels/<name>/drive_cmd`: commanded drive speed along the commanded steer
/// angle (monitor, from the base state).
pub fn wheel_drive_cmd(name: &str) -> String {
    format!("world/robot/wheels/{name}/drive_cmd")
}

/// `world/robot/twist/<source>`: `requested`, `executed`, `actual` or a command source.
pub fn twist(source: &str) -> String {
    format!("world/robot/twist/{source}")
}

/// `world/forces/<side>/<kind>`: `applied`, `estimated`, `f_a`, `f_s`.
pub fn force(side: ArmSide, kind: &str) -> String {
    format!("world/forces/{side}/{kind}")
}

/// `plots/force/<side>/<kind>`: a force magnitude (N).
pub fn plot_force(side: ArmSide, kind: &str) -> String {
    format!("plots/force/{side}/{kind}")
}

/// `plots/can/bus_load/<node>`.
pub fn plot_can_bus_load(node: &str) -> String {
    format!("{PLOT_CAN_BUS_LOAD}/{node}")
}

/// `plots/diag/<node>/<metric>` (a counter or gauge of the node's diagnostics).
pub fn plot_diag(node: &str, metric: &str) -> String {
    format!("{PLOT_DIAG}/{node}/{metric}")
}

/// `plots/monitor/undecodable/<key>`: messages on `<ns>/<key>` that did not decode.
pub fn plot_undecodable(key_in_namespace: &str) -> String {
    format!("{PLOT_MONITOR}/undecodable/{key_in_namespace}")
}

/// `world/robot/arms/<side>/links`.
pub fn arm_links(side: ArmSide) -> String {
    format!("world/robot/arms/{side}/links")
}

/// `world/robot/arms/<side>/gripper`.
pub fn gripper(side: ArmSide) -> String {
    format!("world/robot/arms/{side}/gripper")
}

/// `world/forces/<side>/applied`: the true force the operator applies.
pub fn force_applied(side: ArmSide) -> String {
    force(side, "applied")
}

/// `world/forces/<side>/estimated`: the arm's estimate of the hand force.
pub fn force_estimated(side: ArmSide) -> String {
    force(side, "estimated")
}

/// `plots/force/<side>/applied`: magnitude of the applied force (N).
pub fn plot_force_applied(side: ArmSide) -> String {
    plot_force(side, "applied")
}

/// `plots/force/<side>/estimated`: magnitude of the estimated force (N).
pub fn plot_force_estimated(side: ArmSide) -> String {
    plot_force(side, "estimated")
}

/// `plots/velocity/<axis>/<source>`: e.g. `plots/velocity/x/executed` (m/s; rad/s for
/// `yaw`).
pub fn plot_velocity(axis: &str, source: &str) -> String {
    format!("plots/velocity/{axis}/{source}")
}

/// `plots/latency/<stage>` (ms).
pub fn plot_latency(stage: &str) -> String {
    format!("{PLOT_LATENCY}/{stage}")
}

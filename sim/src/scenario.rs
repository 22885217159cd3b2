//! Scenario files: what one simulated run is (world, robot, operator, rates, options,
//! faults, when it ends), parsed from TOML and validated.
//!
//! The format is documented key by key in `docs/SCENARIOS.md`; in short:
//!
//! ```toml
//! name = "doorway"                  # required
//! description = "free text"         # optional
//! seed = 1                          # default 0: seeds the people (and any noise)
//! world = "doorway"                 # a built-in world name or a file path
//! robot = "irl1"                    # default: the built-in IRL-1 description, or a path
//! start_pose = "start"              # a named pose of the world, default "start"
//! duration_s = 150.0                # required: the longest the run may take
//! estimator_mode = "exact"          # exact (default) | paper | exact_axial
//! gain_set = "default"              # the robot description's gains: default | paper
//!
//! [end]                             # all given conditions must hold at once
//! operator_finished = true          #   the operator reached the end of its path
//! in_region = "return_goal"         #   the robot's centre is in this world region
//! after_visiting = ["goal"]         #   after its centre entered these regions, in order
//!
//! [rates]                           # Hz
//! physics_hz = 1000                 # plants, devices, people (must divide 1 GHz)
//! operator_hz = 100                 # the gamepad operator's decisions (divides physics_hz)
//!
//! [guidance]                        # the controllers' options: run-time parameters of the
//! min_turning_radius = true         #   guide and base nodes (`Scenario::node_params`)
//! spin = true                       # on-the-spot rotation with a raised arm
//! icr_zone = true                   # |y_dot| <= 0.9 |x_dot|
//!
//! [operator]                        # guide | gamepad | scripted
//! kind = "guide"
//! hold = "both"                     # left | right | both
//! path = "guide"                    # a named path of the world
//!
//! [[faults]]                        # optional, any number
//! kind = "command_loss"
//! start_s = 10.0
//! end_s = 10.5
//! ```
//!
//! Relative `world` and `robot` paths are taken from the scenario file's directory. Every
//! table uses `deny_unknown_fields`: a misspelt key is an error, never silently a default.
//! Values are checked after parsing; an error names the field (`rates.operator_hz`,
//! `faults[1].end_s`, `operator.segments[0].end_s`).
//!
//! The scenarios shipped in `sim/scenarios/` are compiled in: [`Scenario::builtin`].

use std::path::{Path, PathBuf};

use handguide_control::estimator::EstimatorMode;
use handguide_protocol::msg::ParamValue;
use handguide_protocol::robot::{ArmSide, DEFAULT_GAIN_SET, DescriptionError, RobotDescription};
use serde::{Deserialize, Serialize};

use crate::people::{
    ForceSegment, GamepadParams, Grip, GuideParams, HandMove, Hold, PeopleError, ScriptedForces,
};
use crate::world::{Pose2, World, WorldError};

/// The scenarios shipped in `sim/scenarios/`, by name.
pub const BUILTIN_SCENARIOS: &[(&str, &str)] = &[
    ("doorway", include_str!("../scenarios/doorway.toml")),
    (
        "doorway-gamepad",
        include_str!("../scenarios/doorway-gamepad.toml"),
    ),
    (
        "pull-both-forward",
        include_str!("../scenarios/pull-both-forward.toml"),
    ),
    (
        "pull-left-forward",
        include_str!("../scenarios/pull-left-forward.toml"),
    ),
    (
        "pull-right-forward",
        include_str!("../scenarios/pull-right-forward.toml"),
    ),
    (
        "pull-sideways",
        include_str!("../scenarios/pull-sideways.toml"),
    ),
    (
        "pull-diagonal",
        include_str!("../scenarios/pull-diagonal.toml"),
    ),
    (
        "push-both-back",
        include_str!("../scenarios/push-both-back.toml"),
    ),
    (
        "turn-in-place-stick",
        include_str!("../scenarios/turn-in-place-stick.toml"),
    ),
    ("let-go", include_str!("../scenarios/let-go.toml")),
    (
        "spin-raised-arm",
        include_str!("../scenarios/spin-raised-arm.toml"),
    ),
];

/// The worlds that can be named instead of given as a path: those shipped in `sim/worlds/`
/// ([`crate::world::SHIPPED_WORLDS`]: `doorway`, the paper's, and the study's `door-75`,
/// `door-80`, `door-100`, `l-corridor`, `u-turn`, `clutter`) and `open` (no walls, one pose
/// `origin` at the origin facing +x, for scripted pulls).
pub const BUILTIN_WORLDS: &[&str] = &[
    "doorway",
    "door-75",
    "door-80",
    "door-100",
    "l-corridor",
    "u-turn",
    "clutter",
    "open",
];

/// A built-in world by name.
pub fn builtin_world(name: &str) -> Option<World> {
    match name {
        "open" => {
            let mut w = World::empty("open");
            w.description = "Open floor, no walls.".to_string();
            w.poses.insert("origin".to_string(), Pose2::ORIGIN);
            Some(w)
        }
        _ => World::shipped(name),
    }
}

/// The robots that can be named instead of given as a path.
pub const BUILTIN_ROBOTS: &[&str] = &["irl1"];

/// The home (rest) pose of both arms: pan 0, tilt −0.45 rad, roll 0, elbow 0.9 rad
/// (Table II `θ4`). The grippers then sit 0.45 m from the shoulders.
pub const DEFAULT_ARM_HOME_RAD: [f64; 4] = [0.0, -0.45, 0.0, 0.9];

/// A scenario that could not be read or is not valid.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("cannot read scenario file {path}: {source}")]
    Io {
        /// The path that was read.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The TOML is malformed or a key is missing, unknown or of the wrong type (the message
    /// names the key and the line).
    #[error("scenario does not parse: {0}")]
    Parse(String),
    /// A field has a value that cannot be right.
    #[error("scenario field `{field}` {reason}")]
    Invalid {
        /// Dotted path of the field, e.g. `rates.operator_hz`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The world the scenario names could not be loaded.
    #[error("scenario field `world` = {source_name:?}: {error}")]
    World {
        /// What the scenario says.
        source_name: String,
        /// Why it failed.
        error: WorldError,
    },
    /// The robot the scenario names could not be loaded.
    #[error("scenario field `robot` = {source_name:?}: {error}")]
    Robot {
        /// What the scenario says.
        source_name: String,
        /// Why it failed.
        error: DescriptionError,
    },
    /// No built-in scenario has this name.
    #[error("no built-in scenario named {name:?} (built-in: {known})")]
    UnknownBuiltin {
        /// The name asked for.
        name: String,
        /// The names that exist.
        known: String,
    },
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> ScenarioError {
    ScenarioError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

fn finite(field: &str, v: f64) -> Result<(), ScenarioError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(invalid(field, format!("must be finite, is {v}")))
    }
}

fn positive(field: &str, v: f64) -> Result<(), ScenarioError> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(invalid(field, format!("must be > 0, is {v}")))
    }
}

fn non_negative(field: &str, v: f64) -> Result<(), ScenarioError> {
    finite(field, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(field, format!("must be >= 0, is {v}")))
    }
}

fn window(field: &str, start_s: f64, end_s: f64) -> Result<(), ScenarioError> {
    non_negative(&format!("{field}.start_s"), start_s)?;
    finite(&format!("{field}.end_s"), end_s)?;
    if end_s > start_s {
        Ok(())
    } else {
        Err(invalid(
            format!("{field}.end_s"),
            format!("must be after start_s = {start_s}, is {end_s}"),
        ))
    }
}

/// When a run is over. Every condition given must hold at the same instant; with none, the
/// run lasts [`Scenario::duration_s`] and counts as completed.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EndConditions {
    /// The operator has reached the end of its path (guide, gamepad) or of its script.
    pub operator_finished: bool,
    /// The robot's centre is inside this named region of the world.
    pub in_region: Option<String>,
    /// Regions the robot's centre must have entered first, in this order.
    pub after_visiting: Vec<String>,
}

impl EndConditions {
    /// True when no condition is given: the run simply lasts its duration.
    pub fn is_time_only(&self) -> bool {
        !self.operator_finished && self.in_region.is_none() && self.after_visiting.is_empty()
    }
}

/// The simulator's rates in hertz. The controllers' rates are the nodes' own (their
/// configs, `deploy/nodes/*.toml`: arm 1 kHz, guide and base 100 Hz, teleop 50 Hz), the
/// same in every way a scenario runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Rates {
    /// Plant, device and people integration rate (must divide 1 GHz so the clock step is
    /// exact).
    pub physics_hz: u32,
    /// How often the gamepad operator decides (moves its sticks); divides `physics_hz`.
    pub operator_hz: u32,
}

impl Default for Rates {
    fn default() -> Self {
        Rates {
            physics_hz: 1000,
            operator_hz: 100,
        }
    }
}

impl Rates {
    /// Checks the rates divide evenly.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        if self.physics_hz == 0 || !1_000_000_000u32.is_multiple_of(self.physics_hz) {
            return Err(invalid(
                "rates.physics_hz",
                format!("must divide 1 000 000 000 (1 GHz), is {}", self.physics_hz),
            ));
        }
        let r = self.operator_hz;
        if r == 0 || r > self.physics_hz || !self.physics_hz.is_multiple_of(r) {
            return Err(invalid(
                "rates.operator_hz",
                format!(
                    "must be a divisor of rates.physics_hz = {}, is {r}",
                    self.physics_hz
                ),
            ));
        }
        Ok(())
    }

    /// Physics steps per loop period of a rate.
    pub fn divider(&self, rate_hz: u32) -> u64 {
        u64::from(self.physics_hz / rate_hz.max(1))
    }
}

/// Which force estimate the guide node uses (see `handguide_control::estimator`; set as its
/// `estimator.mode` parameter).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EstimatorModeSpec {
    /// The paper's virtual spring `k_A`.
    Paper,
    /// The general constrained least squares over every stiff joint (exact in statics; the
    /// guide node's default).
    #[default]
    Exact,
    /// The 3-DOF closed forms (exact axial part from the elbow torque, roll ignored).
    ExactAxial,
}

impl EstimatorModeSpec {
    /// The `estimator.mode` parameter word.
    pub fn param_word(self) -> &'static str {
        match self {
            EstimatorModeSpec::Paper => "paper",
            EstimatorModeSpec::Exact => "exact",
            EstimatorModeSpec::ExactAxial => "exact_axial",
        }
    }

    /// The control core's mode.
    pub fn mode(self) -> EstimatorMode {
        match self {
            EstimatorModeSpec::Paper => EstimatorMode::Paper,
            EstimatorModeSpec::Exact => EstimatorMode::ExactLeastSquares,
            EstimatorModeSpec::ExactAxial => EstimatorMode::ExactAxial,
        }
    }
}

/// How the summed wrench becomes a velocity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MappingSpec {
    /// Eq. 9 corrected, `v = k_f f`, `θ̇ = k_τ τ`.
    Linear,
    /// Mass-damper with the same steady state (`D = 1/k_f`).
    Admittance,
}

/// Options of the guidance stage on top of the robot description's `[guidance]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GuidanceOptions {
    /// Enforce the description's minimum turning radius (paper section VI, 0.35 m).
    pub min_turning_radius: bool,
    /// On-the-spot rotation with an arm raised above the description's tilt threshold.
    pub spin: bool,
    /// The ICR zone `|ẏ| < |ẋ|` (paper section III).
    pub icr_zone: bool,
    /// One-handed guiding: a pull on one gripper turns the robot by its lateral component
    /// (guide `guidance.one_hand_ratio`; off sets it to 0, the paper's full moment).
    pub one_hand: bool,
    /// Overrides the gain set's `k_f` (m/(N·s)).
    pub k_f_m_per_ns: Option<f64>,
    /// Overrides the gain set's `k_τ` (rad/(N·m·s)).
    pub k_tau_rad_per_nms: Option<f64>,
    /// Overrides the gain set's force deadband (N).
    pub deadband_force_n: Option<f64>,
    /// Overrides the gain set's torque deadband (N·m).
    pub deadband_torque_nm: Option<f64>,
    /// Linear law or admittance; absent: the gain set's.
    pub mapping: Option<MappingSpec>,
    /// Virtual mass of the admittance (both linear axes); absent: the gain set's.
    pub admittance_mass_kg: Option<f64>,
    /// Virtual yaw inertia of the admittance; absent: the gain set's.
    pub admittance_yaw_inertia_kgm2: Option<f64>,
}

impl Default for GuidanceOptions {
    fn default() -> Self {
        GuidanceOptions {
            min_turning_radius: true,
            spin: true,
            icr_zone: true,
            one_hand: true,
            k_f_m_per_ns: None,
            k_tau_rad_per_nms: None,
            deadband_force_n: None,
            deadband_torque_nm: None,
            mapping: None,
            admittance_mass_kg: None,
            admittance_yaw_inertia_kgm2: None,
        }
    }
}

impl GuidanceOptions {
    fn validate(&self) -> Result<(), ScenarioError> {
        let opt =
            |field: &str, v: Option<f64>, check: fn(&str, f64) -> Result<(), ScenarioError>| {
                v.map_or(Ok(()), |v| check(field, v))
            };
        opt("guidance.k_f_m_per_ns", self.k_f_m_per_ns, positive)?;
        opt(
            "guidance.k_tau_rad_per_nms",
            self.k_tau_rad_per_nms,
            positive,
        )?;
        opt(
            "guidance.deadband_force_n",
            self.deadband_force_n,
            non_negative,
        )?;
        opt(
            "guidance.deadband_torque_nm",
            self.deadband_torque_nm,
            non_negative,
        )?;
        opt(
            "guidance.admittance_mass_kg",
            self.admittance_mass_kg,
            positive,
        )?;
        opt(
            "guidance.admittance_yaw_inertia_kgm2",
            self.admittance_yaw_inertia_kgm2,
            positive,
        )
    }
}

/// Options of the base's steering controller (the base node's `steering.*` parameters).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SteeringOptions {
    /// Slow the wheels until their steering arrives (default on).
    pub slow_until_aligned: bool,
    /// Add `−d ṡ` to the drive speed of a steering wheel (default off).
    pub compensate_steer_rate: bool,
}

impl Default for SteeringOptions {
    fn default() -> Self {
        SteeringOptions {
            slow_until_aligned: true,
            compensate_steer_rate: false,
        }
    }
}

/// A run-time parameter a scenario sets on one node before the first tick, through the
/// node's parameter interface (`handguide_cores::params::Params` in process,
/// `<ns>/param/<node>` over Zenoh), so a scenario's controller options configure the
/// deployed cores exactly as an operator tuning them would.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeParam {
    /// The node (`guide`, `base`).
    pub node: &'static str,
    /// The parameter name (`estimator.mode`).
    pub name: &'static str,
    /// Its value.
    pub value: ParamValue,
}

/// Who moves the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum OperatorSpec {
    /// A person who walks a path holding one or both grippers (`crate::people::Guide`).
    Guide {
        /// Which gripper(s) the guide holds.
        hold: Hold,
        /// The world path the guide leads the robot along.
        #[serde(default = "default_path")]
        path: String,
        /// Draw the guide's parameters from the seed instead of the defaults.
        #[serde(default)]
        sample_params: bool,
        /// Overrides of individual guide parameters (keys of `GuideParams`).
        #[serde(default)]
        params: toml::Table,
    },
    /// A person driving with the F710 gamepad (`crate::people::GamepadOperator`).
    Gamepad {
        /// The world path the operator drives the robot along.
        #[serde(default = "default_path")]
        path: String,
        /// Draw the operator's parameters from the seed instead of the defaults.
        #[serde(default)]
        sample_params: bool,
        /// Overrides of individual operator parameters (keys of `GamepadParams`).
        #[serde(default)]
        params: toml::Table,
    },
    /// Forces on the grippers from a script (`crate::people::ScriptedForces`).
    Scripted {
        /// The force segments.
        segments: Vec<ForceSegment>,
        /// The hand's grip on a gripper while a segment acts on it (`crate::people::Grip`);
        /// absent: bare forces.
        #[serde(default)]
        grip: Option<Grip>,
        /// The hand moving the grippers it holds (`crate::people::HandMove`; needs `grip`).
        #[serde(default)]
        moves: Vec<HandMove>,
    },
    /// The simulated gamepad's sticks from a script, the enable button held during each
    /// segment and released between them (through the teleop node like the gamepad).
    Sticks {
        /// The stick segments.
        segments: Vec<StickSegment>,
    },
}

/// The sticks of the simulated gamepad over `[start_s, end_s)`, each axis in `[−1, 1]`
/// (x positive to the right, y positive pushed forward), the enable button held.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StickSegment {
    /// Start, s.
    pub start_s: f64,
    /// End, s.
    pub end_s: f64,
    /// Left stick x (the paper's mapping: yaw rate, left turns left).
    #[serde(default)]
    pub left_x: f64,
    /// Right stick x (lateral speed, right moves right).
    #[serde(default)]
    pub right_x: f64,
    /// Right stick y (forward speed).
    #[serde(default)]
    pub right_y: f64,
}

impl StickSegment {
    /// The gamepad state of a script at `t_s`: the active segment's sticks with enable
    /// held, or everything released.
    pub fn state_at(segments: &[StickSegment], t_s: f64) -> crate::people::GamepadState {
        use crate::people::GamepadState;
        match segments.iter().find(|s| t_s >= s.start_s && t_s < s.end_s) {
            Some(s) => {
                let mut g = GamepadState {
                    enable: true,
                    ..GamepadState::RELEASED
                };
                g.axes[GamepadState::LEFT_X] = s.left_x;
                g.axes[GamepadState::RIGHT_X] = s.right_x;
                g.axes[GamepadState::RIGHT_Y] = s.right_y;
                g
            }
            None => GamepadState::RELEASED,
        }
    }
}

fn default_path() -> String {
    "guide".to_string()
}

/// A fault to inject: of the hardware (`can_drop`, `device_silent`, `device_bus_off`,
/// `joint_noise`, `arm_sensor_fault`, played by `SimHardware`) or of the network between
/// the nodes (`command_loss`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Fault {
    /// Every CAN frame is lost with this probability (needs the simulated CAN bus).
    CanDrop {
        /// Probability in `[0, 1]`.
        fraction: f64,
    },
    /// A device (CAN node) stops sending from `at_s` (until `until_s`, or for good); needs the
    /// device emulators.
    DeviceSilent {
        /// CAN node id of the device, as in the robot description.
        can_node: u8,
        /// When it falls silent.
        at_s: f64,
        /// When it comes back (never if absent).
        #[serde(default)]
        until_s: Option<f64>,
    },
    /// A device's CAN controller goes bus-off at `at_s`: it neither sends nor receives, and
    /// the module faults (`BusError`). With `until_s`, its controller is brought back then
    /// (the module stays in fault until its host resets it). Needs the device emulators.
    DeviceBusOff {
        /// CAN node id of the device, as in the robot description.
        can_node: u8,
        /// When it goes bus-off.
        at_s: f64,
        /// When its controller recovers (never if absent).
        #[serde(default)]
        until_s: Option<f64>,
    },
    /// The velocity commands sent in `[start_s, end_s)` are lost on their way to the base: a
    /// fault of the network between the nodes, which the in-process runner's transport
    /// plays (the Zenoh sim node cannot drop its peers' messages and refuses it). The base's
    /// watchdog stops the robot.
    CommandLoss {
        /// Start of the window.
        start_s: f64,
        /// End of the window.
        end_s: f64,
    },
    /// Gaussian noise on every joint angle the joint modules measure (not on the plant).
    JointNoise {
        /// Standard deviation.
        std_rad: f64,
    },
    /// An arm's joint encoders read nothing usable in `[start_s, end_s)`: its joint modules
    /// fault (`EncoderError`, zero torque) at `start_s` and stay faulted (a module fault
    /// that is not the host's doing needs a person); the arm node drops the arm to its safe
    /// state and publishes no joint state for it, so the guide goes on with the other arm.
    ArmSensorFault {
        /// Which arm.
        arm: ArmSide,
        /// Start of the window.
        start_s: f64,
        /// End of the window.
        end_s: f64,
    },
}

impl Fault {
    /// The fault's `kind` as written in the file.
    pub fn kind(&self) -> &'static str {
        match self {
            Fault::CanDrop { .. } => "can_drop",
            Fault::DeviceSilent { .. } => "device_silent",
            Fault::DeviceBusOff { .. } => "device_bus_off",
            Fault::CommandLoss { .. } => "command_loss",
            Fault::JointNoise { .. } => "joint_noise",
            Fault::ArmSensorFault { .. } => "arm_sensor_fault",
        }
    }

    fn validate(&self, field: &str, robot: &RobotDescription) -> Result<(), ScenarioError> {
        match *self {
            Fault::CanDrop { fraction } => {
                finite(&format!("{field}.fraction"), fraction)?;
                if !(0.0..=1.0).contains(&fraction) {
                    return Err(invalid(
                        format!("{field}.fraction"),
                        format!("must be in [0, 1], is {fraction}"),
                    ));
                }
                Ok(())
            }
            Fault::DeviceSilent {
                can_node,
                at_s,
                until_s,
            }
            | Fault::DeviceBusOff {
                can_node,
                at_s,
                until_s,
            } => {
                let nodes = robot
                    .arms
                    .left
                    .joints
                    .iter()
                    .chain(&robot.arms.right.joints)
                    .map(|j| j.can_node)
                    .chain(robot.base.wheels.iter().map(|w| w.can_node));
                if !nodes.clone().any(|n| n == can_node) {
                    let known: Vec<String> = nodes.map(|n| n.to_string()).collect();
                    return Err(invalid(
                        format!("{field}.can_node"),
                        format!(
                            "is {can_node}, not a device of robot {:?} ({})",
                            robot.name,
                            known.join(", ")
                        ),
                    ));
                }
                match until_s {
                    Some(u) => window(field, at_s, u).map_err(|e| match e {
                        ScenarioError::Invalid { field: f, reason } => ScenarioError::Invalid {
                            field: f.replace(".start_s", ".at_s").replace(".end_s", ".until_s"),
                            reason: reason.replace("start_s", "at_s"),
                        },
                        e => e,
                    }),
                    None => non_negative(&format!("{field}.at_s"), at_s),
                }
            }
            Fault::CommandLoss { start_s, end_s }
            | Fault::ArmSensorFault { start_s, end_s, .. } => window(field, start_s, end_s),
            Fault::JointNoise { std_rad } => non_negative(&format!("{field}.std_rad"), std_rad),
        }
    }
}

/// The scenario file exactly as written (before the world and robot are loaded).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// Scenario name.
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Seed of everything random in the run.
    #[serde(default)]
    pub seed: u64,
    /// A built-in world name or a world file path.
    pub world: String,
    /// A built-in robot name or a robot description path.
    #[serde(default = "default_robot")]
    pub robot: String,
    /// The named world pose the robot starts at.
    #[serde(default = "default_start")]
    pub start_pose: String,
    /// The longest the run may last.
    pub duration_s: f64,
    /// When the run is complete.
    #[serde(default)]
    pub end: EndConditions,
    /// Loop rates.
    #[serde(default)]
    pub rates: Rates,
    /// Force estimator mode.
    #[serde(default)]
    pub estimator_mode: EstimatorModeSpec,
    /// The robot description's gain set the guide uses (`guidance.gain_set`): `default`
    /// (its `[guidance]`, also when absent) or a `[gain_sets.<name>]`, e.g. `paper`.
    #[serde(default)]
    pub gain_set: Option<String>,
    /// Guidance options.
    #[serde(default)]
    pub guidance: GuidanceOptions,
    /// Base controller options.
    #[serde(default)]
    pub steering: SteeringOptions,
    /// Arm home pose, one angle per joint (default [`DEFAULT_ARM_HOME_RAD`]).
    #[serde(default)]
    pub arm_home_rad: Option<Vec<f64>>,
    /// Who moves the robot.
    pub operator: OperatorSpec,
    /// Injected faults.
    #[serde(default)]
    pub faults: Vec<Fault>,
}

fn default_robot() -> String {
    "irl1".to_string()
}

fn default_start() -> String {
    "start".to_string()
}

/// The operator, resolved: parameters merged over their defaults.
#[derive(Debug, Clone, PartialEq)]
pub enum Operator {
    /// A guide walking a path.
    Guide {
        /// Which gripper(s).
        hold: Hold,
        /// Path name in the world.
        path: String,
        /// Parameters.
        params: GuideParams,
    },
    /// A gamepad operator.
    Gamepad {
        /// Path name in the world.
        path: String,
        /// Parameters.
        params: GamepadParams,
    },
    /// Scripted forces.
    Scripted {
        /// The segments.
        segments: Vec<ForceSegment>,
        /// The hand's grip while a segment acts (none: bare forces).
        grip: Option<Grip>,
        /// The hand's moves of the grippers it holds.
        moves: Vec<HandMove>,
    },
    /// Scripted gamepad sticks.
    Sticks {
        /// The segments.
        segments: Vec<StickSegment>,
    },
}

impl Operator {
    /// `guide`, `gamepad`, `scripted` or `sticks`.
    pub fn kind(&self) -> &'static str {
        match self {
            Operator::Guide { .. } => "guide",
            Operator::Gamepad { .. } => "gamepad",
            Operator::Scripted { .. } => "scripted",
            Operator::Sticks { .. } => "sticks",
        }
    }
}

/// A loaded, validated scenario: the file's settings with its world and robot.
#[derive(Debug, Clone)]
pub struct Scenario {
    /// The file as written (for reports; `seed` here is the original).
    pub file: ScenarioFile,
    /// Seed of this run (the file's, or an override).
    pub seed: u64,
    /// The world.
    pub world: World,
    /// The robot.
    pub robot: RobotDescription,
    /// The start pose (from `start_pose`).
    pub start: Pose2,
    /// The operator with its parameters resolved.
    pub operator: Operator,
    /// Arm home pose.
    pub arm_home_rad: Vec<f64>,
}

impl Scenario {
    /// Reads, parses and validates a scenario file; relative `world` and `robot` paths are
    /// resolved against the file's directory.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ScenarioError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text, path.parent())
    }

    /// A scenario shipped in `sim/scenarios/` ([`BUILTIN_SCENARIOS`]).
    pub fn builtin(name: &str) -> Result<Self, ScenarioError> {
        let name = name.strip_suffix(".toml").unwrap_or(name);
        let text = BUILTIN_SCENARIOS
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, t)| *t)
            .ok_or_else(|| ScenarioError::UnknownBuiltin {
                name: name.to_string(),
                known: Self::builtin_names().join(", "),
            })?;
        Self::from_toml_str(text, None)
    }

    /// The TOML text of a built-in scenario.
    pub fn builtin_text(name: &str) -> Option<&'static str> {
        let name = name.strip_suffix(".toml").unwrap_or(name);
        BUILTIN_SCENARIOS
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, t)| *t)
    }

    /// Names of the built-in scenarios.
    pub fn builtin_names() -> Vec<&'static str> {
        BUILTIN_SCENARIOS.iter().map(|(n, _)| *n).collect()
    }

    /// A built-in name, else a file path.
    pub fn builtin_or_file(name_or_path: &str) -> Result<Self, ScenarioError> {
        let stem = name_or_path.strip_suffix(".toml").unwrap_or(name_or_path);
        let looks_like_name =
            !name_or_path.contains(['/', '\\']) && !name_or_path.ends_with(".toml");
        let known = BUILTIN_SCENARIOS.iter().any(|(n, _)| *n == stem);
        if !Path::new(name_or_path).exists() && (known || looks_like_name) {
            Self::builtin(stem)
        } else {
            Self::load(name_or_path)
        }
    }

    /// Parses and validates a scenario from TOML text. `base_dir` resolves relative world
    /// and robot paths (the current directory if `None`).
    pub fn from_toml_str(text: &str, base_dir: Option<&Path>) -> Result<Self, ScenarioError> {
        let file: ScenarioFile =
            toml::from_str(text).map_err(|e| ScenarioError::Parse(e.to_string()))?;
        Self::from_file(file, base_dir)
    }

    /// Validates a parsed file and loads its world and robot.
    pub fn from_file(file: ScenarioFile, base_dir: Option<&Path>) -> Result<Self, ScenarioError> {
        let resolve = |s: &str| -> PathBuf {
            let p = Path::new(s);
            match base_dir {
                Some(d) if p.is_relative() => d.join(p),
                _ => p.to_path_buf(),
            }
        };
        if file.name.trim().is_empty() {
            return Err(invalid("name", "must not be empty"));
        }
        let world = if let Some(w) = builtin_world(&file.world) {
            w
        } else {
            World::load(resolve(&file.world)).map_err(|error| ScenarioError::World {
                source_name: file.world.clone(),
                error,
            })?
        };
        let robot = if BUILTIN_ROBOTS.contains(&file.robot.as_str()) {
            RobotDescription::irl1()
        } else {
            RobotDescription::load(resolve(&file.robot)).map_err(|error| ScenarioError::Robot {
                source_name: file.robot.clone(),
                error,
            })?
        };
        let start = world.pose(&file.start_pose).ok_or_else(|| {
            invalid(
                "start_pose",
                format!(
                    "is {:?}, not a pose of world {:?} ({})",
                    file.start_pose,
                    world.name,
                    world.poses.keys().cloned().collect::<Vec<_>>().join(", ")
                ),
            )
        })?;
        positive("duration_s", file.duration_s)?;
        file.rates.validate()?;
        file.guidance.validate()?;
        if let Some(set) = &file.gain_set
            && robot.gain_set(set).is_none()
        {
            let mut known = vec![DEFAULT_GAIN_SET.to_owned()];
            known.extend(robot.gain_sets.keys().cloned());
            return Err(invalid(
                "gain_set",
                format!(
                    "is {set:?}, not a gain set of robot {:?} ({})",
                    robot.name,
                    known.join(", ")
                ),
            ));
        }
        let region = |field: String, name: &str| -> Result<(), ScenarioError> {
            if world.region(name).is_some() {
                Ok(())
            } else {
                Err(invalid(
                    field,
                    format!(
                        "is {name:?}, not a region of world {:?} ({})",
                        world.name,
                        world.regions.keys().cloned().collect::<Vec<_>>().join(", ")
                    ),
                ))
            }
        };
        if let Some(r) = &file.end.in_region {
            region("end.in_region".to_string(), r)?;
        }
        for (i, r) in file.end.after_visiting.iter().enumerate() {
            region(format!("end.after_visiting[{i}]"), r)?;
        }
        let dof_left = robot.arms.left.joints.len();
        let dof_right = robot.arms.right.joints.len();
        let arm_home_rad = match &file.arm_home_rad {
            Some(h) => h.clone(),
            None if dof_left == DEFAULT_ARM_HOME_RAD.len() => DEFAULT_ARM_HOME_RAD.to_vec(),
            None => robot
                .arms
                .left
                .joints
                .iter()
                .map(|j| j.impedance.neutral_rad)
                .collect(),
        };
        if arm_home_rad.len() != dof_left || dof_left != dof_right {
            return Err(invalid(
                "arm_home_rad",
                format!(
                    "must have one angle per joint ({dof_left} left, {dof_right} right), has {}",
                    arm_home_rad.len()
                ),
            ));
        }
        for (i, (q, j)) in arm_home_rad.iter().zip(&robot.arms.left.joints).enumerate() {
            finite(&format!("arm_home_rad[{i}]"), *q)?;
            if !(j.limits.min_rad..=j.limits.max_rad).contains(q) {
                return Err(invalid(
                    format!("arm_home_rad[{i}]"),
                    format!(
                        "= {q} is outside joint `{}`'s limits [{}, {}]",
                        j.name, j.limits.min_rad, j.limits.max_rad
                    ),
                ));
            }
        }
        let path = |field: &str, name: &str| -> Result<(), ScenarioError> {
            match world.path(name) {
                Some(_) => Ok(()),
                None => Err(invalid(
                    field,
                    format!(
                        "is {name:?}, not a path of world {:?} ({})",
                        world.name,
                        world.paths.keys().cloned().collect::<Vec<_>>().join(", ")
                    ),
                )),
            }
        };
        let operator = match &file.operator {
            OperatorSpec::Guide {
                hold,
                path: p,
                sample_params,
                params,
            } => {
                path("operator.path", p)?;
                let base = if *sample_params {
                    GuideParams::sample(file.seed)
                } else {
                    GuideParams::default()
                };
                let params = overlay(base, params, "operator.params")?;
                params.validate().map_err(people_error("operator.params"))?;
                Operator::Guide {
                    hold: *hold,
                    path: p.clone(),
                    params,
                }
            }
            OperatorSpec::Gamepad {
                path: p,
                sample_params,
                params,
            } => {
                path("operator.path", p)?;
                let base = if *sample_params {
                    GamepadParams::sample(file.seed)
                } else {
                    GamepadParams::default()
                };
                let params = overlay(base, params, "operator.params")?;
                params.validate().map_err(people_error("operator.params"))?;
                Operator::Gamepad {
                    path: p.clone(),
                    params,
                }
            }
            OperatorSpec::Sticks { segments } => Operator::Sticks {
                segments: segments.clone(),
            },
            OperatorSpec::Scripted {
                segments,
                grip,
                moves,
            } => {
                if let Some(g) = grip {
                    g.validate("grip").map_err(people_error("operator"))?;
                }
                for (i, m) in moves.iter().enumerate() {
                    m.validate(&format!("[{i}]"))
                        .map_err(people_error("operator.moves"))?;
                }
                if !moves.is_empty() && grip.is_none() {
                    return Err(invalid(
                        "operator.moves",
                        "a hand moves a gripper through its grip: give `operator.grip`",
                    ));
                }
                for (i, s) in segments.iter().enumerate() {
                    let f = format!("operator.segments[{i}]");
                    window(&f, s.start_s, s.end_s)?;
                    for (k, v) in s.force_n.iter().enumerate() {
                        finite(&format!("{f}.force_n[{k}]"), *v)?;
                    }
                }
                Operator::Scripted {
                    segments: segments.clone(),
                    grip: *grip,
                    moves: moves.clone(),
                }
            }
        };
        if let OperatorSpec::Sticks { segments } = &file.operator {
            for (i, s) in segments.iter().enumerate() {
                let f = format!("operator.segments[{i}]");
                window(&f, s.start_s, s.end_s)?;
                for (name, v) in [
                    ("left_x", s.left_x),
                    ("right_x", s.right_x),
                    ("right_y", s.right_y),
                ] {
                    finite(&format!("{f}.{name}"), v)?;
                    if !(-1.0..=1.0).contains(&v) {
                        return Err(invalid(
                            format!("{f}.{name}"),
                            format!("must be in [-1, 1], is {v}"),
                        ));
                    }
                }
            }
        }
        if let Operator::Scripted { segments, .. } = &operator {
            ScriptedForces::new(segments.clone()).map_err(people_error("operator.segments"))?;
        }
        for (i, f) in file.faults.iter().enumerate() {
            f.validate(&format!("faults[{i}]"), &robot)?;
        }
        Ok(Scenario {
            seed: file.seed,
            world,
            robot,
            start,
            operator,
            arm_home_rad,
            file,
        })
    }

    /// The scenario name.
    pub fn name(&self) -> &str {
        &self.file.name
    }

    /// Advice on what this valid scenario will do that its author most likely did not mean
    /// (a bare scripted force that rests an arm on its tilt stop: [`advice`]); empty when
    /// there is none. The simulators log each piece as a warning before they run.
    pub fn advice(&self) -> Vec<Advice> {
        advice::advise(self)
    }

    /// The same scenario with another seed (a guide with `sample_params` is re-sampled).
    pub fn with_seed(mut self, seed: u64) -> Result<Self, ScenarioError> {
        self.seed = seed;
        match (&self.file.operator, &mut self.operator) {
            (
                OperatorSpec::Guide {
                    sample_params: true,
                    params: overrides,
                    ..
                },
                Operator::Guide { params, .. },
            ) => {
                *params = overlay(GuideParams::sample(seed), overrides, "operator.params")?;
                params.validate().map_err(people_error("operator.params"))?;
            }
            (
                OperatorSpec::Gamepad {
                    sample_params: true,
                    params: overrides,
                    ..
                },
                Operator::Gamepad { params, .. },
            ) => {
                *params = overlay(GamepadParams::sample(seed), overrides, "operator.params")?;
                params.validate().map_err(people_error("operator.params"))?;
            }
            _ => {}
        }
        Ok(self)
    }

    /// The run-time parameters this scenario's controller options set, in order (see
    /// [`NodeParam`]): each option that differs from the nodes' defaults (an option at its
    /// default sets nothing, so a scenario of defaults runs against any node configuration,
    /// secured ones included). The ICR zone and the minimum turning radius are mitigations
    /// both guidance and the base apply, so turning one off sets both nodes.
    pub fn node_params(&self) -> Vec<NodeParam> {
        let f = &self.file;
        let g = &f.guidance;
        let mut v = Vec::new();
        let mut p = |node, name, value| v.push(NodeParam { node, name, value });
        if f.estimator_mode != EstimatorModeSpec::default() {
            p(
                "guide",
                "estimator.mode",
                ParamValue::Text(f.estimator_mode.param_word().into()),
            );
        }
        // The set first: the individual overrides below apply on top of it.
        if let Some(set) = &f.gain_set
            && set != DEFAULT_GAIN_SET
        {
            p("guide", "guidance.gain_set", ParamValue::Text(set.clone()));
        }
        if !g.min_turning_radius {
            p(
                "guide",
                "guidance.min_turning_radius_m",
                ParamValue::F64(0.0),
            );
            p("base", "limits.min_turning_radius_m", ParamValue::F64(0.0));
        }
        if !g.icr_zone {
            p("guide", "guidance.icr_zone_ratio", ParamValue::F64(0.0));
            p("base", "limits.icr_zone_ratio", ParamValue::F64(0.0));
        }
        if !g.spin {
            p("guide", "guidance.spin", ParamValue::Bool(false));
        }
        if !g.one_hand {
            p("guide", "guidance.one_hand_ratio", ParamValue::F64(0.0));
        }
        let f64s = [
            ("guidance.k_f_m_per_ns", g.k_f_m_per_ns),
            ("guidance.k_tau_rad_per_nms", g.k_tau_rad_per_nms),
            ("guidance.deadband_force_n", g.deadband_force_n),
            ("guidance.deadband_torque_nm", g.deadband_torque_nm),
            ("guidance.admittance.mass_kg", g.admittance_mass_kg),
            (
                "guidance.admittance.yaw_inertia_kgm2",
                g.admittance_yaw_inertia_kgm2,
            ),
        ];
        for (name, v) in f64s {
            if let Some(v) = v {
                p("guide", name, ParamValue::F64(v));
            }
        }
        if let Some(m) = g.mapping {
            let word = match m {
                MappingSpec::Linear => "linear",
                MappingSpec::Admittance => "admittance",
            };
            p("guide", "guidance.mapping", ParamValue::Text(word.into()));
        }
        if !f.steering.slow_until_aligned {
            p(
                "base",
                "steering.slow_until_aligned_rad",
                ParamValue::F64(0.0),
            );
        }
        if f.steering.compensate_steer_rate {
            p(
                "base",
                "steering.compensate_steer_rate",
                ParamValue::Bool(true),
            );
        }
        v
    }
}

/// Maps a people error to a scenario error under `prefix`.
fn people_error(prefix: &'static str) -> impl Fn(PeopleError) -> ScenarioError {
    move |e| match e {
        PeopleError::Invalid { field, reason } => {
            let sep = if field.starts_with('[') { "" } else { "." };
            invalid(format!("{prefix}{sep}{field}"), reason)
        }
    }
}

/// `base` with the keys of `overrides` replaced; an unknown key or a wrong type is an error
/// naming `field.key`.
fn overlay<T>(base: T, overrides: &toml::Table, field: &str) -> Result<T, ScenarioError>
where
    T: Serialize + for<'de> Deserialize<'de>,
{
    if overrides.is_empty() {
        return Ok(base);
    }
    let mut table = toml::Table::try_from(&base)
        .map_err(|e| invalid(field, format!("cannot hold the defaults: {e}")))?;
    for (k, v) in overrides {
        if !table.contains_key(k) {
            let known: Vec<&str> = table.keys().map(String::as_str).collect();
            return Err(invalid(
                format!("{field}.{k}"),
                format!("is not a parameter (known: {})", known.join(", ")),
            ));
        }
        table.insert(k.clone(), v.clone());
    }
    toml::Value::Table(table)
        .try_into()
        .map_err(|e| invalid(field, format!("does not fit: {e}")))
}

pub mod advice;
pub use advice::Advice;

#[cfg(test)]
mod tests;

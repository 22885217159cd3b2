//! Robot description: the geometry, inertia, impedance and limits of one robot, loaded from a
//! TOML file such as `deploy/robots/irl1.toml`.
//!
//! This module is the only place in the crate that reads files. Everything is SI: metres,
//! radians, kilograms, newtons, seconds; the unit is in every field name. Frames follow the
//! paper: `{B}` is the base frame at floor level under the base centre, x forward, y left,
//! z up. Arm kinematics use Craig's modified Denavit-Hartenberg convention (paper Table I):
//! frame `i` is reached from frame `i-1` by `Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i) Tz(d_i)`,
//! and each [`DhRow`] holds `alpha_{i-1}`, `a_{i-1}`, `d_i` and a constant offset added to the
//! joint angle.
//!
//! [`RobotDescription::from_toml_str`] parses and then validates; an invalid file yields a
//! [`DescriptionError`] that names the offending field (`arms.left.joints[3].limits.max_rad`).

use serde::{Deserialize, Serialize};
use std::path::Path;

/// Which arm. Left is +y in `{B}`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ArmSide {
    /// The arm on the robot's left (+y).
    Left,
    /// The arm on the robot's right (-y).
    Right,
}

impl ArmSide {
    /// Both sides, left first.
    pub const BOTH: [ArmSide; 2] = [ArmSide::Left, ArmSide::Right];

    /// Lower-case name used in key expressions and files (`left`, `right`).
    pub fn as_str(self) -> &'static str {
        match self {
            ArmSide::Left => "left",
            ArmSide::Right => "right",
        }
    }
}

impl std::fmt::Display for ArmSide {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What a joint does in the force estimator (paper section II, docs/DESIGN.md §4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum JointRole {
    /// Shoulder pan (paper joint 1): vertical axis, stiff (`k1 > 0`).
    Pan,
    /// Shoulder tilt (paper joint 2): free, zero stiffness, gravity compensated.
    Tilt,
    /// Shoulder roll (IRL-1 only): kept stiff so tilt and elbow axes stay parallel.
    Roll,
    /// Elbow tilt (paper joint 3, IRL-1 joint 4): stiff, slightly bent at rest.
    Elbow,
}

/// One row of a modified DH table (Craig). See the module docs for the convention.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DhRow {
    /// `alpha_{i-1}`: angle from `Z_{i-1}` to `Z_i` about `X_{i-1}`.
    pub alpha_rad: f64,
    /// `a_{i-1}`: distance from `Z_{i-1}` to `Z_i` along `X_{i-1}`.
    pub a_m: f64,
    /// `d_i`: distance from `X_{i-1}` to `X_i` along `Z_i`.
    pub d_m: f64,
    /// Constant added to the joint coordinate: `theta_i = q_i + theta_offset_rad`.
    #[serde(default)]
    pub theta_offset_rad: f64,
}

/// Position and angle limits of one revolute joint.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointLimits {
    /// Lowest joint angle.
    pub min_rad: f64,
    /// Highest joint angle.
    pub max_rad: f64,
    /// Largest speed the module reports or is asked for.
    pub max_velocity_radps: f64,
    /// Largest torque the actuator may be commanded (absolute value).
    pub max_torque_nm: f64,
}

/// Mass properties of the link that joint `i` moves, expressed in joint frame `i`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkInertial {
    /// Link mass.
    pub mass_kg: f64,
    /// Centre of mass in the joint's own frame.
    pub com_m: [f64; 3],
    /// Inertia about the centre of mass, axes of the joint frame:
    /// `[ixx, iyy, izz, ixy, ixz, iyz]`.
    pub inertia_kgm2: [f64; 6],
}

/// The joint-space impedance of one joint: `tau = k (q_ref - q) - b q_dot` (+ gravity).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointImpedance {
    /// Spring stiffness `k` (paper Table II); 0 for a free joint.
    pub stiffness_nm_per_rad: f64,
    /// Viscous damping `b`.
    pub damping_nms_per_rad: f64,
    /// Spring rest angle (paper's neutral `theta_i`).
    pub neutral_rad: f64,
}

/// One arm joint: kinematics, limits, mass of the link it carries, impedance, CAN address.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointDescription {
    /// Human name (`shoulder_pan`, ...), used in logs and errors.
    pub name: String,
    /// Role in the estimator.
    pub role: JointRole,
    /// DH row leading to this joint's frame.
    pub dh: DhRow,
    /// Joint limits.
    pub limits: JointLimits,
    /// The link this joint moves.
    pub link: LinkInertial,
    /// Impedance gains and rest angle.
    pub impedance: JointImpedance,
    /// CAN node id of the joint's controller module (1..=63).
    pub can_node: u8,
}

/// A rigid mount: translation then roll-pitch-yaw (applied as `Rz(yaw) Ry(pitch) Rx(roll)`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mount {
    /// Translation of the child frame's origin in the parent frame.
    pub xyz_m: [f64; 3],
    /// Roll, pitch, yaw of the child frame in the parent frame.
    #[serde(default)]
    pub rpy_rad: [f64; 3],
}

/// Fixed transform from the last joint frame to the hand point `{H}` (a modified DH row with
/// no joint variable).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToolDescription {
    /// `alpha` of the fixed row.
    #[serde(default)]
    pub alpha_rad: f64,
    /// `a` of the fixed row: distance along the last joint's X axis (the forearm).
    pub a_m: f64,
    /// `d` of the fixed row.
    #[serde(default)]
    pub d_m: f64,
    /// Mass of the gripper, at `{H}`.
    pub gripper_mass_kg: f64,
}

/// One compliant arm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmDescription {
    /// Pose of the arm's frame 0 in `{B}` (`base_from_arm0`).
    pub base_from_arm0: Mount,
    /// Joints from the shoulder outward.
    pub joints: Vec<JointDescription>,
    /// The hand point `{H}`.
    pub tool: ToolDescription,
}

impl ArmDescription {
    /// Index of the first joint with the given role.
    pub fn joint_index(&self, role: JointRole) -> Option<usize> {
        self.joints.iter().position(|j| j.role == role)
    }
}

/// Both arms.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Arms {
    /// Left arm (+y).
    pub left: ArmDescription,
    /// Right arm (-y).
    pub right: ArmDescription,
}

impl Arms {
    /// The arm on `side`.
    pub fn get(&self, side: ArmSide) -> &ArmDescription {
        match side {
            ArmSide::Left => &self.left,
            ArmSide::Right => &self.right,
        }
    }
}

/// One AZIMUT-3 wheel module: a steering axis fixed to the chassis and a wheel whose contact
/// point is offset sideways from that axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WheelDescription {
    /// Human name (`front_left`, ...).
    pub name: String,
    /// Where the steering axis meets the floor, in `{B}`.
    pub steer_axis_xy_m: [f64; 2],
    /// Signed offset of the contact point from the steering axis along the wheel's left
    /// normal `(-sin s, cos s)`, where `s` is the steer angle.
    pub contact_offset_m: f64,
    /// Wheel radius.
    pub radius_m: f64,
    /// Lowest steer angle the chassis allows (0 = rolling along +x of `{B}`).
    pub steer_min_rad: f64,
    /// Highest steer angle the chassis allows.
    pub steer_max_rad: f64,
    /// Steering actuator speed limit.
    pub max_steer_rate_radps: f64,
    /// Drive speed limit at the contact point.
    pub max_drive_speed_mps: f64,
    /// Drive acceleration limit at the contact point.
    pub max_drive_accel_mps2: f64,
    /// CAN node id of the wheel module (1..=63).
    pub can_node: u8,
}

/// The base footprint, an axis-aligned rectangle in `{B}` (the chassis; arms excluded).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Footprint {
    /// Rear edge.
    pub x_min_m: f64,
    /// Front edge.
    pub x_max_m: f64,
    /// Right edge.
    pub y_min_m: f64,
    /// Left edge.
    pub y_max_m: f64,
}

/// The AZIMUT-3 base.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaseDescription {
    /// Mass of the whole robot carried by the base.
    pub mass_kg: f64,
    /// Yaw inertia of the whole robot about the base centre.
    pub yaw_inertia_kgm2: f64,
    /// The chassis outline.
    pub footprint: Footprint,
    /// The four wheel modules.
    pub wheels: Vec<WheelDescription>,
}

/// Velocity limits of the base (paper section III: 0.45 m/s, 0.50 rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VelocityLimits {
    /// Limit on the planar speed `sqrt(x_dot^2 + y_dot^2)`.
    pub max_linear_mps: f64,
    /// Limit on `|theta_dot|`.
    pub max_angular_radps: f64,
}

/// Parameters of force estimation and force-to-velocity mapping: the gains in force (the
/// default set) and what no gain set changes. The paper's Table II values are the gain set
/// `paper` ([`RobotDescription::gain_sets`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GuidanceParams {
    /// Virtual spring constant `k_A` between shoulder tilt joint and hand (the paper
    /// estimator's only parameter).
    pub k_a_n_per_m: f64,
    /// Force to linear velocity gain `k_f`.
    pub k_f_m_per_ns: f64,
    /// Torque to angular velocity gain `k_tau` (Table II's `k_r`).
    pub k_tau_rad_per_nms: f64,
    /// Forces below this magnitude are ignored.
    pub deadband_force_n: f64,
    /// Torques below this magnitude are ignored.
    pub deadband_torque_nm: f64,
    /// The mass-damper mapping with the linear law's steady state; absent: the linear law
    /// (eq. 9).
    #[serde(default)]
    pub admittance: Option<AdmittanceGains>,
    /// Minimum turning radius when moving (0 disables), paper section VI: 0.35 m.
    pub min_turning_radius_m: f64,
    /// Shoulder tilt above which an arm commands on-the-spot rotation (section VI).
    pub spin_tilt_threshold_rad: f64,
    /// Yaw rate of on-the-spot rotation per newton pushed around a raised arm's pan axis,
    /// whatever the lever arm (absent: [`DEFAULT_SPIN_GAIN_RADPS_PER_N`]).
    #[serde(default = "default_spin_gain")]
    pub spin_gain_radps_per_n: f64,
    /// One-handed guiding: while the weaker arm's planar force is below this fraction of the
    /// stronger's, the stronger arm's pull turns the robot as a leash at the hand would, by
    /// its lateral component only, blending back to the full moment as the other hand joins
    /// in (0 disables; absent: [`DEFAULT_ONE_HAND_RATIO`]; docs/DESIGN.md §4.7).
    #[serde(default = "default_one_hand_ratio")]
    pub one_hand_ratio: f64,
}

/// The default spin gain: a 10 N push turns the robot at 0.3 rad/s, 17 N at its 0.5 rad/s
/// limit (docs/DESIGN.md §4.6).
pub const DEFAULT_SPIN_GAIN_RADPS_PER_N: f64 = 0.03;

fn default_spin_gain() -> f64 {
    DEFAULT_SPIN_GAIN_RADPS_PER_N
}

/// The default one-hand ratio: the other hand counts fully as guiding from 30 % of the
/// stronger hand's force (a differential pull of 10 N against 3 N still steers as the paper's
/// moment says).
pub const DEFAULT_ONE_HAND_RATIO: f64 = 0.3;

fn default_one_hand_ratio() -> f64 {
    DEFAULT_ONE_HAND_RATIO
}

impl GuidanceParams {
    /// The gains in force, as a set.
    pub fn gains(&self) -> GainSet {
        GainSet {
            k_f_m_per_ns: self.k_f_m_per_ns,
            k_tau_rad_per_nms: self.k_tau_rad_per_nms,
            deadband_force_n: self.deadband_force_n,
            deadband_torque_nm: self.deadband_torque_nm,
            admittance: self.admittance,
        }
    }

    /// These parameters with the gains of `set` (everything else kept).
    pub fn with_gains(&self, set: &GainSet) -> GuidanceParams {
        GuidanceParams {
            k_f_m_per_ns: set.k_f_m_per_ns,
            k_tau_rad_per_nms: set.k_tau_rad_per_nms,
            deadband_force_n: set.deadband_force_n,
            deadband_torque_nm: set.deadband_torque_nm,
            admittance: set.admittance,
            ..*self
        }
    }
}

/// The virtual body of the admittance mapping, `M v̇ + D v = F` per axis, whose damping is
/// `1 / k_f` (`1 / k_tau` in yaw): the steady state is the linear law, reached with the time
/// constants `M k_f` and `I k_tau`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdmittanceGains {
    /// Virtual mass `M` of both linear axes.
    pub mass_kg: f64,
    /// Virtual yaw inertia `I`.
    pub yaw_inertia_kgm2: f64,
}

/// A named set of guidance gains (`[gain_sets.<name>]`): what the guide's
/// `guidance.gain_set` parameter and a scenario's `gain_set` select instead of the
/// description's `[guidance]` gains.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainSet {
    /// `k_f`, m/(N·s).
    pub k_f_m_per_ns: f64,
    /// `k_tau`, rad/(N·m·s).
    pub k_tau_rad_per_nms: f64,
    /// Force deadband, N.
    pub deadband_force_n: f64,
    /// Torque deadband, N·m.
    pub deadband_torque_nm: f64,
    /// The admittance mapping; absent: the linear law.
    #[serde(default)]
    pub admittance: Option<AdmittanceGains>,
}

impl GainSet {
    fn validate(&self, at: &str) -> Result<(), DescriptionError> {
        non_negative(&format!("{at}.k_f_m_per_ns"), self.k_f_m_per_ns)?;
        non_negative(&format!("{at}.k_tau_rad_per_nms"), self.k_tau_rad_per_nms)?;
        non_negative(&format!("{at}.deadband_force_n"), self.deadband_force_n)?;
        non_negative(&format!("{at}.deadband_torque_nm"), self.deadband_torque_nm)?;
        if let Some(a) = &self.admittance {
            positive(&format!("{at}.admittance.mass_kg"), a.mass_kg)?;
            positive(
                &format!("{at}.admittance.yaw_inertia_kgm2"),
                a.yaw_inertia_kgm2,
            )?;
            // The admittance's damping is 1 / k: a zero gain has none.
            positive(&format!("{at}.k_f_m_per_ns"), self.k_f_m_per_ns)?;
            positive(&format!("{at}.k_tau_rad_per_nms"), self.k_tau_rad_per_nms)?;
        }
        Ok(())
    }
}

/// The name that selects the description's own `[guidance]` gains (no set may take it).
pub const DEFAULT_GAIN_SET: &str = "default";

/// A whole robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotDescription {
    /// Robot name, also the default Zenoh namespace.
    pub name: String,
    /// Gravity acceleration (positive, acting along -z of `{B}`).
    pub gravity_mps2: f64,
    /// The two arms.
    pub arms: Arms,
    /// The base.
    pub base: BaseDescription,
    /// Base velocity limits.
    pub limits: VelocityLimits,
    /// Estimation and mapping parameters.
    pub guidance: GuidanceParams,
    /// Alternative guidance gains by name (`paper`: Table II), selected at run time.
    #[serde(default)]
    pub gain_sets: std::collections::BTreeMap<String, GainSet>,
}

/// A robot description that could not be read or is not valid.
#[derive(Debug, thiserror::Error)]
pub enum DescriptionError {
    /// The file could not be read.
    #[error("cannot read robot description {path}: {source}")]
    Io {
        /// The path that was read.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The TOML is malformed or a field is missing, unknown or of the wrong type.
    #[error("robot description does not parse: {0}")]
    Parse(String),
    /// A field has a value that cannot be right.
    #[error("robot description field `{field}` {reason}")]
    Invalid {
        /// Dotted path of the field, e.g. `arms.left.joints[1].limits.min_rad`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> DescriptionError {
    DescriptionError::Invalid {
        field: field.into(),
        reason: reason.into(),
    }
}

/// Checks that every value is finite; `f` visits `(field, value)` pairs.
fn finite(field: &str, v: f64) -> Result<(), DescriptionError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(invalid(field, format!("must be finite, is {v}")))
    }
}

fn positive(field: &str, v: f64) -> Result<(), DescriptionError> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(invalid(field, format!("must be > 0, is {v}")))
    }
}

fn non_negative(field: &str, v: f64) -> Result<(), DescriptionError> {
    finite(field, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(field, format!("must be >= 0, is {v}")))
    }
}

fn can_node(field: &str, id: u8) -> Result<(), DescriptionError> {
    if (1..=63).contains(&id) {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("must be a CAN node id in 1..=63, is {id}"),
        ))
    }
}

impl RobotDescription {
    /// Reads, parses and validates a robot description file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, DescriptionError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| DescriptionError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text)
    }

    /// Parses and validates a robot description from TOML text.
    pub fn from_toml_str(text: &str) -> Result<Self, DescriptionError> {
        let desc: RobotDescription =
            toml::from_str(text).map_err(|e| DescriptionError::Parse(e.to_string()))?;
        desc.validate()?;
        Ok(desc)
    }

    /// The IRL-1 description shipped in `deploy/robots/irl1.toml`, compiled in so that tests,
    /// benchmarks and the embedded run need no file on disk.
    pub fn irl1() -> Self {
        // The file is part of this repository and is validated by a unit test below, so a
        // failure here is a build defect, not an input error.
        #[allow(clippy::expect_used)]
        Self::from_toml_str(IRL1_TOML).expect("deploy/robots/irl1.toml is valid")
    }

    /// The gains named `name`: [`DEFAULT_GAIN_SET`] is the description's `[guidance]`, any
    /// other a `[gain_sets.<name>]`; `None` if there is no such set.
    pub fn gain_set(&self, name: &str) -> Option<GainSet> {
        if name == DEFAULT_GAIN_SET {
            Some(self.guidance.gains())
        } else {
            self.gain_sets.get(name).copied()
        }
    }

    /// Checks every field for values that cannot be right. Called by the loaders.
    pub fn validate(&self) -> Result<(), DescriptionError> {
        if self.name.is_empty()
            || !self
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            return Err(invalid(
                "name",
                "must be non-empty ASCII letters, digits, '_' or '-' (it is a key expression chunk)",
            ));
        }
        positive("gravity_mps2", self.gravity_mps2)?;
        let mut nodes: Vec<(u8, String)> = Vec::new();
        for side in ArmSide::BOTH {
            self.arms
                .get(side)
                .validate(&format!("arms.{side}"), &mut nodes)?;
        }
        self.base.validate("base", &mut nodes)?;
        positive("limits.max_linear_mps", self.limits.max_linear_mps)?;
        positive("limits.max_angular_radps", self.limits.max_angular_radps)?;
        let g = &self.guidance;
        positive("guidance.k_a_n_per_m", g.k_a_n_per_m)?;
        g.gains().validate("guidance")?;
        for (name, set) in &self.gain_sets {
            let at = format!("gain_sets.{name}");
            if name == DEFAULT_GAIN_SET
                || name.is_empty()
                || !name
                    .chars()
                    .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
            {
                return Err(invalid(
                    at,
                    format!(
                        "a gain set's name must be lower-case letters, digits or '_' and not {DEFAULT_GAIN_SET:?}"
                    ),
                ));
            }
            set.validate(&at)?;
        }
        non_negative("guidance.min_turning_radius_m", g.min_turning_radius_m)?;
        finite(
            "guidance.spin_tilt_threshold_rad",
            g.spin_tilt_threshold_rad,
        )?;
        if !(g.spin_gain_radps_per_n.is_finite() && (0.0..=1.0).contains(&g.spin_gain_radps_per_n))
        {
            return Err(invalid(
                "guidance.spin_gain_radps_per_n",
                format!("must be in [0, 1], is {}", g.spin_gain_radps_per_n),
            ));
        }
        if !(g.one_hand_ratio.is_finite() && (0.0..=1.0).contains(&g.one_hand_ratio)) {
            return Err(invalid(
                "guidance.one_hand_ratio",
                format!("must be in [0, 1], is {}", g.one_hand_ratio),
            ));
        }
        Ok(())
    }
}

impl ArmDescription {
    fn validate(&self, at: &str, nodes: &mut Vec<(u8, String)>) -> Result<(), DescriptionError> {
        for (i, v) in self.base_from_arm0.xyz_m.iter().enumerate() {
            finite(&format!("{at}.base_from_arm0.xyz_m[{i}]"), *v)?;
        }
        for (i, v) in self.base_from_arm0.rpy_rad.iter().enumerate() {
            finite(&format!("{at}.base_from_arm0.rpy_rad[{i}]"), *v)?;
        }
        // A joint state holds at most MAX_JOINTS values (`msg::JointValues`).
        if self.joints.is_empty() || self.joints.len() > crate::msg::bounds::MAX_JOINTS {
            return Err(invalid(
                format!("{at}.joints"),
                format!("must list 1 to 7 joints, lists {}", self.joints.len()),
            ));
        }
        for role in [JointRole::Pan, JointRole::Tilt, JointRole::Elbow] {
            let n = self.joints.iter().filter(|j| j.role == role).count();
            if n != 1 {
                return Err(invalid(
                    format!("{at}.joints"),
                    format!("must have exactly one joint with role {role:?}, has {n}"),
                ));
            }
        }
        for (i, j) in self.joints.iter().enumerate() {
            let f = format!("{at}.joints[{i}]");
            if j.name.is_empty() {
                return Err(invalid(format!("{f}.name"), "must not be empty"));
            }
            finite(&format!("{f}.dh.alpha_rad"), j.dh.alpha_rad)?;
            finite(&format!("{f}.dh.a_m"), j.dh.a_m)?;
            finite(&format!("{f}.dh.d_m"), j.dh.d_m)?;
            finite(&format!("{f}.dh.theta_offset_rad"), j.dh.theta_offset_rad)?;
            finite(&format!("{f}.limits.min_rad"), j.limits.min_rad)?;
            finite(&format!("{f}.limits.max_rad"), j.limits.max_rad)?;
            if j.limits.min_rad >= j.limits.max_rad {
                return Err(invalid(
                    format!("{f}.limits.max_rad"),
                    format!(
                        "must be greater than min_rad ({} >= {})",
                        j.limits.min_rad, j.limits.max_rad
                    ),
                ));
            }
            positive(
                &format!("{f}.limits.max_velocity_radps"),
                j.limits.max_velocity_radps,
            )?;
            positive(&format!("{f}.limits.max_torque_nm"), j.limits.max_torque_nm)?;
            non_negative(&format!("{f}.link.mass_kg"), j.link.mass_kg)?;
            for (k, v) in j.link.com_m.iter().enumerate() {
                finite(&format!("{f}.link.com_m[{k}]"), *v)?;
            }
            for (k, v) in j.link.inertia_kgm2.iter().enumerate() {
                finite(&format!("{f}.link.inertia_kgm2[{k}]"), *v)?;
            }
            for (k, v) in j.link.inertia_kgm2[..3].iter().enumerate() {
                non_negative(&format!("{f}.link.inertia_kgm2[{k}]"), *v)?;
            }
            non_negative(
                &format!("{f}.impedance.stiffness_nm_per_rad"),
                j.impedance.stiffness_nm_per_rad,
            )?;
            non_negative(
                &format!("{f}.impedance.damping_nms_per_rad"),
                j.impedance.damping_nms_per_rad,
            )?;
            finite(
                &format!("{f}.impedance.neutral_rad"),
                j.impedance.neutral_rad,
            )?;
            if !(j.limits.min_rad..=j.limits.max_rad).contains(&j.impedance.neutral_rad) {
                return Err(invalid(
                    format!("{f}.impedance.neutral_rad"),
                    format!(
                        "must lie within the joint limits [{}, {}], is {}",
                        j.limits.min_rad, j.limits.max_rad, j.impedance.neutral_rad
                    ),
                ));
            }
            let stiff = j.impedance.stiffness_nm_per_rad > 0.0;
            match j.role {
                JointRole::Tilt if stiff => {
                    return Err(invalid(
                        format!("{f}.impedance.stiffness_nm_per_rad"),
                        "must be 0 for the free shoulder tilt joint (paper section II)",
                    ));
                }
                JointRole::Pan | JointRole::Elbow | JointRole::Roll if !stiff => {
                    return Err(invalid(
                        format!("{f}.impedance.stiffness_nm_per_rad"),
                        "must be > 0: the estimator reads forces from this joint's spring",
                    ));
                }
                _ => {}
            }
            can_node(&format!("{f}.can_node"), j.can_node)?;
            register_node(nodes, j.can_node, &format!("{f}.can_node"))?;
        }
        positive(&format!("{at}.tool.a_m"), self.tool.a_m)?;
        finite(&format!("{at}.tool.alpha_rad"), self.tool.alpha_rad)?;
        finite(&format!("{at}.tool.d_m"), self.tool.d_m)?;
        non_negative(
            &format!("{at}.tool.gripper_mass_kg"),
            self.tool.gripper_mass_kg,
        )?;
        Ok(())
    }
}

fn register_node(
    nodes: &mut Vec<(u8, String)>,
    id: u8,
    field: &str,
) -> Result<(), DescriptionError> {
    if let Some((_, other)) = nodes.iter().find(|(n, _)| *n == id) {
        return Err(invalid(
            field,
            format!("CAN node id {id} is already used by `{other}`"),
        ));
    }
    nodes.push((id, field.to_string()));
    Ok(())
}

impl BaseDescription {
    fn validate(&self, at: &str, nodes: &mut Vec<(u8, String)>) -> Result<(), DescriptionError> {
        positive(&format!("{at}.mass_kg"), self.mass_kg)?;
        positive(&format!("{at}.yaw_inertia_kgm2"), self.yaw_inertia_kgm2)?;
        let fp = &self.footprint;
        for (name, v) in [
            ("x_min_m", fp.x_min_m),
            ("x_max_m", fp.x_max_m),
            ("y_min_m", fp.y_min_m),
            ("y_max_m", fp.y_max_m),
        ] {
            finite(&format!("{at}.footprint.{name}"), v)?;
        }
        if fp.x_min_m >= 0.0 || fp.x_max_m <= 0.0 || fp.y_min_m >= 0.0 || fp.y_max_m <= 0.0 {
            return Err(invalid(
                format!("{at}.footprint"),
                "must contain the base origin strictly inside (x_min < 0 < x_max, y_min < 0 < y_max)",
            ));
        }
        if self.wheels.len() != 4 {
            return Err(invalid(
                format!("{at}.wheels"),
                format!(
                    "AZIMUT-3 has 4 wheel modules, the file lists {}",
                    self.wheels.len()
                ),
            ));
        }
        for (i, w) in self.wheels.iter().enumerate() {
            let f = format!("{at}.wheels[{i}]");
            if w.name.is_empty() {
                return Err(invalid(format!("{f}.name"), "must not be empty"));
            }
            finite(&format!("{f}.steer_axis_xy_m[0]"), w.steer_axis_xy_m[0])?;
            finite(&format!("{f}.steer_axis_xy_m[1]"), w.steer_axis_xy_m[1])?;
            finite(&format!("{f}.contact_offset_m"), w.contact_offset_m)?;
            positive(&format!("{f}.radius_m"), w.radius_m)?;
            finite(&format!("{f}.steer_min_rad"), w.steer_min_rad)?;
            finite(&format!("{f}.steer_max_rad"), w.steer_max_rad)?;
            let span = w.steer_max_rad - w.steer_min_rad;
            if span < std::f64::consts::PI {
                return Err(invalid(
                    format!("{f}.steer_max_rad"),
                    format!(
                        "the steering range must span at least pi rad so every rolling direction is reachable, spans {span}"
                    ),
                ));
            }
            if span >= 2.0 * std::f64::consts::PI {
                return Err(invalid(
                    format!("{f}.steer_max_rad"),
                    format!("the steering range must span less than 2 pi rad, spans {span}"),
                ));
            }
            positive(&format!("{f}.max_steer_rate_radps"), w.max_steer_rate_radps)?;
            positive(&format!("{f}.max_drive_speed_mps"), w.max_drive_speed_mps)?;
            positive(&format!("{f}.max_drive_accel_mps2"), w.max_drive_accel_mps2)?;
            can_node(&format!("{f}.can_node"), w.can_node)?;
            register_node(nodes, w.can_node, &format!("{f}.can_node"))?;
        }
        Ok(())
    }
}

/// The text of `deploy/robots/irl1.toml`.
pub const IRL1_TOML: &str = include_str!("../../deploy/robots/irl1.toml");

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_irl1_is_valid_and_matches_table_ii() {
        let d = RobotDescription::from_toml_str(IRL1_TOML).unwrap();
        assert_eq!(d.guidance.k_a_n_per_m, 150.0);
        // Table II's k_f, k_r with the linear law: the gain set `paper`.
        let paper = d.gain_set("paper").unwrap();
        assert_eq!(paper.k_f_m_per_ns, 0.03);
        assert_eq!(paper.k_tau_rad_per_nms, 0.08);
        assert_eq!(paper.admittance, None);
        assert_eq!(d.gain_set(DEFAULT_GAIN_SET), Some(d.guidance.gains()));
        assert_eq!(d.gain_set("nope"), None);
        // Applying a set changes the gains only.
        let g = d.guidance.with_gains(&paper);
        assert_eq!(g.gains(), paper);
        assert_eq!(g.k_a_n_per_m, d.guidance.k_a_n_per_m);
        assert_eq!(g.min_turning_radius_m, d.guidance.min_turning_radius_m);
        assert_eq!(d.limits.max_linear_mps, 0.45);
        assert_eq!(d.limits.max_angular_radps, 0.50);
        for side in ArmSide::BOTH {
            let arm = d.arms.get(side);
            assert_eq!(arm.joints.len(), 4, "IRL-1 arms have 4 DOF");
            let pan = &arm.joints[arm.joint_index(JointRole::Pan).unwrap()];
            let tilt = &arm.joints[arm.joint_index(JointRole::Tilt).unwrap()];
            let roll = &arm.joints[arm.joint_index(JointRole::Roll).unwrap()];
            let elbow = &arm.joints[arm.joint_index(JointRole::Elbow).unwrap()];
            assert_eq!(pan.impedance.stiffness_nm_per_rad, 10.0);
            assert_eq!(pan.impedance.neutral_rad, 0.0);
            assert_eq!(tilt.impedance.stiffness_nm_per_rad, 0.0);
            assert_eq!(roll.impedance.stiffness_nm_per_rad, 5.0);
            assert_eq!(elbow.impedance.stiffness_nm_per_rad, 5.0);
            assert_eq!(elbow.impedance.neutral_rad, 0.9);
        }
        // 60 cm wide with the arms close (paper section IV).
        let fp = d.base.footprint;
        assert!((fp.y_max_m - fp.y_min_m - 0.60).abs() < 1e-12);
    }

    fn with(edit: impl Fn(&mut toml::Table)) -> Result<RobotDescription, DescriptionError> {
        let mut t: toml::Table = toml::from_str(IRL1_TOML).unwrap();
        edit(&mut t);
        RobotDescription::from_toml_str(&toml::to_string(&t).unwrap())
    }

    fn field_of(e: DescriptionError) -> String {
        match e {
            DescriptionError::Invalid { field, .. } => field,
            other => panic!("expected Invalid, got {other}"),
        }
    }

    #[test]
    fn bad_values_name_their_field() {
        let e = with(|t| {
            t["arms"]["left"]["joints"][1]["impedance"]
                .as_table_mut()
                .unwrap()
                .insert("stiffness_nm_per_rad".into(), 3.0.into());
        })
        .unwrap_err();
        assert_eq!(
            field_of(e),
            "arms.left.joints[1].impedance.stiffness_nm_per_rad"
        );

        let e = with(|t| {
            t["arms"]["right"]["joints"][3]["limits"]
                .as_table_mut()
                .unwrap()
                .insert("max_rad".into(), (-5.0).into());
        })
        .unwrap_err();
        assert_eq!(field_of(e), "arms.right.joints[3].limits.max_rad");

        let e = with(|t| {
            t["limits"]
                .as_table_mut()
                .unwrap()
                .insert("max_linear_mps".into(), f64::NAN.into());
        })
        .unwrap_err();
        assert_eq!(field_of(e), "limits.max_linear_mps");

        let e = with(|t| {
            t["base"]["wheels"][2]
                .as_table_mut()
                .unwrap()
                .insert("can_node".into(), 1.into());
        })
        .unwrap_err();
        assert_eq!(field_of(e), "base.wheels[2].can_node");
    }

    #[test]
    fn unknown_and_missing_fields_are_parse_errors_naming_the_key() {
        let e = with(|t| {
            t["guidance"]
                .as_table_mut()
                .unwrap()
                .insert("k_q".into(), 1.0.into());
        })
        .unwrap_err();
        assert!(
            matches!(&e, DescriptionError::Parse(m) if m.contains("k_q")),
            "{e}"
        );

        let e = with(|t| {
            t["guidance"].as_table_mut().unwrap().remove("k_f_m_per_ns");
        })
        .unwrap_err();
        assert!(
            matches!(&e, DescriptionError::Parse(m) if m.contains("k_f_m_per_ns")),
            "{e}"
        );
    }

    #[test]
    fn missing_file_is_an_io_error_with_the_path() {
        let e = RobotDescription::load("/nonexistent/robot.toml").unwrap_err();
        assert!(e.to_string().contains("/nonexistent/robot.toml"));
    }

    #[test]
    fn gain_sets_are_validated_naming_the_field() {
        let bad = |from: &str, to: &str| {
            assert!(IRL1_TOML.contains(from), "{from}");
            RobotDescription::from_toml_str(&IRL1_TOML.replace(from, to))
                .unwrap_err()
                .to_string()
        };
        let e = bad("[gain_sets.paper]", "[gain_sets.default]");
        assert!(e.contains("gain_sets.default"), "{e}");
        let e = bad("[gain_sets.paper]", "[gain_sets.Paper]");
        assert!(e.contains("gain_sets.Paper"), "{e}");
        let e = bad("k_f_m_per_ns = 0.03", "k_f_m_per_ns = -0.03");
        assert!(e.contains("gain_sets.paper.k_f_m_per_ns"), "{e}");
        let e = bad("mass_kg = 30.0", "mass_kg = 0.0");
        assert!(e.contains("guidance.admittance.mass_kg"), "{e}");
        let e = bad(
            "deadband_torque_nm = 0.3\n\n",
            "deadband_torque_nm = 0.3\nextra = 1\n\n",
        );
        assert!(e.contains("extra"), "{e}");
    }
}

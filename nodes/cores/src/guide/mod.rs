//! The guide node's pure core: both arms' joint states → force estimates → one base velocity
//! command (paper section II, docs/DESIGN.md §4), with the staleness rules that keep a dead upstream
//! from ever looking alive.
//!
//! - Each arm's latest joint state is kept with `t_ref = min(receive time, stamp)` (a delayed
//!   message cannot extend its own life). An arm is *fresh* while `now − t_ref ≤ stale`.
//! - A fresh arm is estimated ([`Estimator`]); a stale one, or one whose positions the
//!   estimator refuses, contributes [`ArmGuidanceInput::INVALID`] (nothing).
//! - Both arms stale: the step returns **no command** (the node publishes nothing, so the
//!   base's watchdog stops the robot) and the admittance state is reset, so guidance
//!   restarts from rest. A command is only ever computed from joint states that are fresh at
//!   that step; nothing old is republished.

mod event_loop;
pub use event_loop::{GuideLoop, GuideOutput};

#[cfg(any(test, feature = "test-support"))]
pub mod statics;

use handguide_control::estimator::Estimator;
use handguide_control::estimator::{EstimatorMode, ForceEstimate};
use handguide_control::guidance::{
    AdmittanceParams, ArmGuidanceInput, Guidance, GuidanceConfig, GuidanceOutput, Twist2,
    VelocityMapping,
};
use handguide_protocol::msg::{self, ArmSide, ArmWrench, JointState, ParamValue, bounds};
use handguide_protocol::robot::{
    AdmittanceGains, DEFAULT_GAIN_SET, GainSet, JointRole, RobotDescription, VelocityLimits,
};
use handguide_protocol::{Header, NodeName};

use crate::inbox::Counters;
use crate::params::{ParamError, Params, as_bool, as_f64, as_text, check_range};

/// What the core needs besides the robot description.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuideCoreConfig {
    /// Step period, ns.
    pub period_ns: u64,
    /// Joint-state staleness limit, ns.
    pub stale_ns: u64,
    /// Initial estimator mode.
    pub estimator_mode: EstimatorMode,
    /// While an arm is fresh and nobody guides, publish zero commands, holding the base
    /// against the lower-priority sources (`nav`, `scripted`); when false, publish nothing
    /// then (run-time parameter `guidance.hold_when_idle`), so that a navigator (the ROS 2
    /// `cmd_vel`, docs/ROS2.md) can drive until a person takes hold again.
    pub hold_when_idle: bool,
}

/// A step whose command is below these (and not a spin) is "idle" for
/// [`GuideCoreConfig::hold_when_idle`]: 1 mm/s, 1 mrad/s, well below what a pull above the
/// deadband commands at once (the linear law's step at the deadband edge, or the admittance's
/// first step: tens of mm/s).
pub const IDLE_LINEAR_MPS: f64 = 1e-3;
/// See [`IDLE_LINEAR_MPS`].
pub const IDLE_ANGULAR_RADPS: f64 = 1e-3;

impl Default for GuideCoreConfig {
    /// 100 Hz, 50 ms staleness, the least-squares estimator (exact in statics on IRL-1's
    /// arm, docs/ESTIMATOR.md); the paper's is `estimator_mode = "paper"`.
    fn default() -> Self {
        GuideCoreConfig {
            period_ns: 10_000_000,
            stale_ns: 50_000_000,
            estimator_mode: EstimatorMode::ExactLeastSquares,
            hold_when_idle: true,
        }
    }
}

/// An estimator mode's parameter word.
pub fn mode_name(m: EstimatorMode) -> &'static str {
    match m {
        EstimatorMode::Paper => "paper",
        EstimatorMode::ExactAxial => "exact_axial",
        EstimatorMode::ExactLeastSquares => "exact",
    }
}

/// Reads an estimator mode word: `paper`, `exact_axial`, `exact` (least squares).
pub fn parse_mode(s: &str) -> Result<EstimatorMode, String> {
    match s {
        "paper" => Ok(EstimatorMode::Paper),
        "exact_axial" => Ok(EstimatorMode::ExactAxial),
        "exact" => Ok(EstimatorMode::ExactLeastSquares),
        other => Err(format!(
            "estimator mode {other:?}: expected paper, exact_axial or exact"
        )),
    }
}

#[derive(Debug, Clone)]
struct Latest {
    q_rad: handguide_protocol::msg::JointValues,
    t_ref_ns: u64,
}

/// The result of one step.
#[derive(Debug, Clone, PartialEq)]
pub struct GuideStep {
    /// The command to publish; `None`: publish nothing (both arms stale).
    pub cmd: Option<Twist2>,
    /// Each fresh arm's wrench (header to be stamped), `[left, right]`.
    pub wrenches: [Option<ArmWrench>; 2],
    /// What guidance did, when it ran.
    pub guidance: Option<GuidanceOutput>,
}

/// Which mapping guidance uses; the admittance's damping follows `k_f`, `k_τ`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Mapping {
    admittance: bool,
    mass_kg: f64,
    yaw_inertia_kgm2: f64,
}

/// The admittance's virtual body when the description has none (used once
/// `guidance.mapping` is set to `admittance`).
const FALLBACK_ADMITTANCE: AdmittanceGains = AdmittanceGains {
    mass_kg: 20.0,
    yaw_inertia_kgm2: 2.0,
};

impl Mapping {
    /// The mapping of a gain set: its admittance, or the linear law keeping the virtual
    /// body `keep` for a later switch.
    fn of(set: &GainSet, keep: AdmittanceGains) -> Mapping {
        let a = set.admittance.unwrap_or(keep);
        Mapping {
            admittance: set.admittance.is_some(),
            mass_kg: a.mass_kg,
            yaw_inertia_kgm2: a.yaw_inertia_kgm2,
        }
    }
}

/// Joint-state → command logic of the guide node.
#[derive(Debug, Clone)]
pub struct GuideCore {
    config: GuideCoreConfig,
    estimators: [Estimator; 2],
    guidance: Guidance,
    mapping: Mapping,
    spin_threshold_rad: f64,
    robot_limits: VelocityLimits,
    /// The description's gain sets (`guidance.gain_set`), `default` included.
    gain_sets: Vec<(String, GainSet)>,
    /// The set last applied.
    gain_set: String,
    latest: [Option<Latest>; 2],
    last_step_ns: Option<u64>,
    counters: Counters,
}

fn side_index(side: ArmSide) -> usize {
    match side {
        ArmSide::Left => 0,
        ArmSide::Right => 1,
    }
}

fn refused(e: impl std::fmt::Display) -> ParamError {
    ParamError::Refused(e.to_string())
}

impl GuideCore {
    /// A core for `robot` with the guidance gains of its description's `[guidance]` (the
    /// gain set `default`).
    pub fn new(robot: &RobotDescription, config: GuideCoreConfig) -> Result<Self, String> {
        let est = |side| {
            Estimator::new(robot.arms.get(side), robot.gravity_mps2, &robot.guidance)
                .map(|mut e| {
                    e.set_mode(config.estimator_mode);
                    e
                })
                .map_err(|e| format!("{side} arm estimator: {e}"))
        };
        let guidance = Guidance::from_description(&robot.guidance, &robot.limits)
            .map_err(|e| e.to_string())?;
        Ok(GuideCore {
            config,
            estimators: [est(ArmSide::Left)?, est(ArmSide::Right)?],
            guidance,
            mapping: Mapping::of(&robot.guidance.gains(), FALLBACK_ADMITTANCE),
            spin_threshold_rad: robot.guidance.spin_tilt_threshold_rad,
            robot_limits: robot.limits,
            gain_sets: std::iter::once((DEFAULT_GAIN_SET.to_owned(), robot.guidance.gains()))
                .chain(robot.gain_sets.iter().map(|(n, g)| (n.clone(), *g)))
                .collect(),
            gain_set: DEFAULT_GAIN_SET.to_owned(),
            latest: [None, None],
            last_step_ns: None,
            counters: Counters::default(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &GuideCoreConfig {
        &self.config
    }

    /// Guidance's configuration in force.
    pub fn guidance_config(&self) -> &GuidanceConfig {
        self.guidance.config()
    }

    /// The estimator of one arm.
    pub fn estimator(&self, side: ArmSide) -> &Estimator {
        &self.estimators[side_index(side)]
    }

    /// The core's counters (`guide.*`).
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// A joint state that passed the receive checks, received at `rx_ns`.
    pub fn on_joint_state(&mut self, js: &JointState, rx_ns: u64) {
        let i = side_index(js.side);
        self.latest[i] = Some(Latest {
            q_rad: js.position_rad.clone(),
            t_ref_ns: rx_ns.min(js.header.stamp_ns),
        });
    }

    /// Whether `side`'s latest joint state is fresh at `now_ns` (not if it was taken in at a
    /// later time: the guide's clock went backward, its age is unknown).
    pub fn is_fresh(&self, side: ArmSide, now_ns: u64) -> bool {
        self.latest[side_index(side)]
            .as_ref()
            .is_some_and(|l| crate::inbox::fresh_at(now_ns, l.t_ref_ns, self.config.stale_ns))
    }

    /// One step at `now_ns`.
    pub fn step(&mut self, now_ns: u64) -> GuideStep {
        let dt_s = match self.last_step_ns {
            Some(t) => (now_ns.saturating_sub(t) as f64 * 1e-9).clamp(0.0, 0.1),
            None => self.config.period_ns as f64 * 1e-9,
        };
        self.last_step_ns = Some(now_ns);
        let mut inputs = [ArmGuidanceInput::INVALID; 2];
        let mut wrenches: [Option<ArmWrench>; 2] = [None, None];
        let mut any_fresh = false;
        for (i, side) in ArmSide::BOTH.into_iter().enumerate() {
            if !self.is_fresh(side, now_ns) {
                continue;
            }
            any_fresh = true;
            let Some(latest) = &self.latest[i] else {
                continue;
            };
            match self.estimators[i].estimate(&latest.q_rad) {
                Ok(e) => match wrench_of(side, &e) {
                    Some(w) => {
                        count_estimate(&mut self.counters, &e);
                        inputs[i] = e.guidance_input();
                        wrenches[i] = Some(w);
                    }
                    None => {
                        self.counters.incr("guide.estimate_out_of_bounds");
                        wrenches[i] = Some(invalid_wrench(side, &e));
                    }
                },
                Err(e) => {
                    self.counters.incr("guide.estimate_errors");
                    tracing::debug!(%side, error = %e, "joint state refused by the estimator");
                }
            }
        }
        if !any_fresh {
            self.guidance.reset();
            self.counters.incr("guide.steps_silent");
            return GuideStep {
                cmd: None,
                wrenches,
                guidance: None,
            };
        }
        let out = self.guidance.step(&inputs, dt_s);
        let idle = !out.spin
            && out.twist.x_mps.hypot(out.twist.y_mps) < IDLE_LINEAR_MPS
            && out.twist.yaw_radps.abs() < IDLE_ANGULAR_RADPS;
        if idle && !self.config.hold_when_idle {
            // Nobody guides: yield the base (the admittance's remainder is below the idle
            // bounds, so resetting it changes nothing a person could feel).
            self.guidance.reset();
            self.counters.incr("guide.steps_yielded");
            return GuideStep {
                cmd: None,
                wrenches,
                guidance: Some(out),
            };
        }
        GuideStep {
            cmd: Some(out.twist),
            wrenches,
            guidance: Some(out),
        }
    }

    fn rebuild(&mut self, mut c: GuidanceConfig, mapping: Mapping) -> Result<(), ParamError> {
        c.mapping = if mapping.admittance {
            VelocityMapping::Admittance(
                AdmittanceParams::matching_linear(
                    mapping.mass_kg,
                    mapping.yaw_inertia_kgm2,
                    c.k_f_m_per_ns,
                    c.k_tau_rad_per_nms,
                )
                .map_err(refused)?,
            )
        } else {
            VelocityMapping::Linear
        };
        self.guidance.set_config(c).map_err(refused)?;
        self.mapping = mapping;
        Ok(())
    }

    /// `estimator.<side>.<joint>.<field>` of a stiff joint: its arm, its index and the field
    /// (`stiffness_nm_per_rad` or `reference_rad`).
    fn stiff_joint<'n>(&self, name: &'n str) -> Option<(usize, usize, &'n str)> {
        let rest = name.strip_prefix("estimator.")?;
        let (rest, field) = rest.rsplit_once('.')?;
        if !matches!(field, "stiffness_nm_per_rad" | "reference_rad") {
            return None;
        }
        let (side, joint) = rest.split_once('.')?;
        let s = ArmSide::BOTH.iter().position(|x| x.as_str() == side)?;
        let model = self.estimators[s].model();
        let j = model.joints().iter().position(|d| d.name == joint)?;
        (model.joints()[j].role != JointRole::Tilt).then_some((s, j, field))
    }
}

/// Counts why an estimate carries no force (`guide.estimate_invalid.<reason>`, the
/// estimator's [`InvalidReason::word`]), or that it was read past a spring on its stop
/// (`guide.estimate_read_past_stop`) or is the springs' saturated reading with too many on
/// their stops (`guide.estimate_saturated`), so a monitor can tell a held arm the robot
/// cannot read from one it does not follow.
///
/// [`InvalidReason::word`]: handguide_control::estimator::InvalidReason::word
fn count_estimate(counters: &mut Counters, e: &ForceEstimate) {
    use handguide_control::estimator::InvalidReason as R;
    let name = match e.invalid_reason() {
        Some(R::JointAtLimit { .. }) => "guide.estimate_invalid.joint_at_limit",
        Some(R::PanMomentArmTooSmall { .. }) => "guide.estimate_invalid.pan_moment_arm_too_small",
        Some(R::ElbowMomentArmTooSmall { .. }) => {
            "guide.estimate_invalid.elbow_moment_arm_too_small"
        }
        Some(R::IllConditioned { .. }) => "guide.estimate_invalid.ill_conditioned",
        Some(R::DegenerateGeometry) => "guide.estimate_invalid.degenerate_geometry",
        None if !e.conditioning.read_past_stops.is_empty() => "guide.estimate_read_past_stop",
        None if !e.conditioning.saturated_stops.is_empty() => "guide.estimate_saturated",
        None => return,
    };
    counters.incr(name);
}

fn wrench_of(side: ArmSide, e: &ForceEstimate) -> Option<ArmWrench> {
    let v3 = |v: &nalgebra::Vector3<f64>| [v.x, v.y, v.z];
    let w = ArmWrench {
        header: Header::new(placeholder(), 0, 0),
        side,
        force_base_n: v3(&e.hand_force_n),
        torque_base_z_nm: e.base_wrench.torque_nm.z,
        f_a_base_n: v3(&e.axial_force_n),
        f_s_base_n: v3(&e.side_force_n),
        hand_in_base_m: v3(&e.hand_position_m),
        shoulder_tilt_rad: e.shoulder_tilt_rad,
        pan_torque_nm: e.pan_torque_nm,
        mode: match e.mode {
            EstimatorMode::Paper => msg::EstimatorMode::Paper,
            _ => msg::EstimatorMode::Exact,
        },
        valid: e.is_valid(),
    };
    use handguide_protocol::Message;
    w.validate().is_ok().then_some(w)
}

/// The wrench of an estimate whose values exceed the wire bounds: zero, flagged invalid.
fn invalid_wrench(side: ArmSide, e: &ForceEstimate) -> ArmWrench {
    let clamp = |v: f64, r: handguide_protocol::validate::Range| {
        if v.is_finite() {
            v.clamp(r.min, r.max)
        } else {
            0.0
        }
    };
    let p = &e.hand_position_m;
    ArmWrench {
        header: Header::new(placeholder(), 0, 0),
        side,
        force_base_n: [0.0; 3],
        torque_base_z_nm: 0.0,
        f_a_base_n: [0.0; 3],
        f_s_base_n: [0.0; 3],
        hand_in_base_m: [p.x, p.y, p.z].map(|v| clamp(v, bounds::ROBOT_POINT_M)),
        shoulder_tilt_rad: clamp(e.shoulder_tilt_rad, bounds::ANGLE_RAD),
        pan_torque_nm: 0.0,
        mode: match e.mode {
            EstimatorMode::Paper => msg::EstimatorMode::Paper,
            _ => msg::EstimatorMode::Exact,
        },
        valid: false,
    }
}

fn placeholder() -> NodeName {
    NodeName::new("guide").unwrap_or_else(|_| unreachable!("\"guide\" is a valid node name"))
}

/// Guidance parameters: name, getter.
const GUIDANCE_F64: [&str; 10] = [
    "guidance.k_f_m_per_ns",
    "guidance.k_tau_rad_per_nms",
    "guidance.deadband_force_n",
    "guidance.deadband_torque_nm",
    "guidance.max_linear_mps",
    "guidance.max_angular_radps",
    "guidance.min_turning_radius_m",
    "guidance.icr_zone_ratio",
    "guidance.spin_gain_radps_per_n",
    "guidance.one_hand_ratio",
];

impl Params for GuideCore {
    fn param_names(&self) -> Vec<String> {
        let mut v: Vec<String> = GUIDANCE_F64.iter().map(|s| (*s).to_owned()).collect();
        v.extend(
            [
                "guidance.spin",
                "guidance.spin_tilt_threshold_rad",
                "guidance.hold_when_idle",
                "guidance.gain_set",
                "guidance.mapping",
                "guidance.admittance.mass_kg",
                "guidance.admittance.yaw_inertia_kgm2",
                "estimator.mode",
                "estimator.k_a_n_per_m",
            ]
            .map(str::to_owned),
        );
        for (s, side) in ArmSide::BOTH.into_iter().enumerate() {
            for j in self.estimators[s].model().joints() {
                if j.role != JointRole::Tilt {
                    for field in ["stiffness_nm_per_rad", "reference_rad"] {
                        v.push(format!("estimator.{}.{}.{field}", side.as_str(), j.name));
                    }
                }
            }
        }
        v
    }

    fn get_param(&self, name: &str) -> Option<ParamValue> {
        let c = self.guidance.config();
        let f = ParamValue::F64;
        Some(match name {
            "guidance.k_f_m_per_ns" => f(c.k_f_m_per_ns),
            "guidance.k_tau_rad_per_nms" => f(c.k_tau_rad_per_nms),
            "guidance.deadband_force_n" => f(c.deadband_force_n),
            "guidance.deadband_torque_nm" => f(c.deadband_torque_nm),
            "guidance.max_linear_mps" => f(c.limits.max_linear_mps),
            "guidance.max_angular_radps" => f(c.limits.max_angular_radps),
            "guidance.min_turning_radius_m" => f(c.limits.min_turning_radius_m.unwrap_or(0.0)),
            "guidance.icr_zone_ratio" => f(c.limits.icr_zone_ratio.unwrap_or(0.0)),
            "guidance.spin_gain_radps_per_n" => f(c.spin_gain_radps_per_n),
            "guidance.one_hand_ratio" => f(c.one_hand_ratio),
            "guidance.spin" => ParamValue::Bool(c.spin_tilt_threshold_rad.is_some()),
            "guidance.spin_tilt_threshold_rad" => f(self.spin_threshold_rad),
            "guidance.hold_when_idle" => ParamValue::Bool(self.config.hold_when_idle),
            "guidance.gain_set" => ParamValue::Text(self.gain_set.clone()),
            "guidance.mapping" => ParamValue::Text(
                if self.mapping.admittance {
                    "admittance"
                } else {
                    "linear"
                }
                .into(),
            ),
            "guidance.admittance.mass_kg" => f(self.mapping.mass_kg),
            "guidance.admittance.yaw_inertia_kgm2" => f(self.mapping.yaw_inertia_kgm2),
            "estimator.mode" => ParamValue::Text(mode_name(self.estimators[0].mode()).into()),
            "estimator.k_a_n_per_m" => f(self.estimators[0].k_a()),
            _ => {
                let (s, j, field) = self.stiff_joint(name)?;
                let e = &self.estimators[s];
                f(match field {
                    "reference_rad" => e.reference_rad()[j],
                    _ => e.stiffness_nm_per_rad()[j],
                })
            }
        })
    }

    fn set_param(&mut self, name: &str, value: &ParamValue) -> Result<(), ParamError> {
        let mut c = *self.guidance.config();
        let mut m = self.mapping;
        match name {
            "guidance.k_f_m_per_ns" => {
                c.k_f_m_per_ns = check_range(name, as_f64(name, value)?, 0.0, 1.0)?
            }
            "guidance.k_tau_rad_per_nms" => {
                c.k_tau_rad_per_nms = check_range(name, as_f64(name, value)?, 0.0, 10.0)?
            }
            "guidance.deadband_force_n" => {
                c.deadband_force_n = check_range(name, as_f64(name, value)?, 0.0, 100.0)?
            }
            "guidance.deadband_torque_nm" => {
                c.deadband_torque_nm = check_range(name, as_f64(name, value)?, 0.0, 100.0)?
            }
            "guidance.max_linear_mps" => {
                let max = self.robot_limits.max_linear_mps;
                c.limits.max_linear_mps = check_range(name, as_f64(name, value)?, 0.01, max)?
            }
            "guidance.max_angular_radps" => {
                let max = self.robot_limits.max_angular_radps;
                c.limits.max_angular_radps = check_range(name, as_f64(name, value)?, 0.01, max)?
            }
            "guidance.min_turning_radius_m" => {
                let r = check_range(name, as_f64(name, value)?, 0.0, 10.0)?;
                c.limits.min_turning_radius_m = (r > 0.0).then_some(r);
            }
            "guidance.icr_zone_ratio" => {
                // 0 turns the zone off (as the base's `limits.icr_zone_ratio`).
                let r = check_range(name, as_f64(name, value)?, 0.0, 0.99)?;
                c.limits.icr_zone_ratio = (r > 0.0).then_some(r);
            }
            "guidance.spin_gain_radps_per_n" => {
                c.spin_gain_radps_per_n = check_range(name, as_f64(name, value)?, 0.0, 1.0)?
            }
            "guidance.one_hand_ratio" => {
                // 0 turns one-handed guiding off (the paper's full moment always).
                c.one_hand_ratio = check_range(name, as_f64(name, value)?, 0.0, 1.0)?
            }
            "guidance.spin" => {
                c.spin_tilt_threshold_rad = as_bool(name, value)?.then_some(self.spin_threshold_rad)
            }
            "guidance.spin_tilt_threshold_rad" => {
                let t = check_range(name, as_f64(name, value)?, 0.0, 1.6)?;
                if c.spin_tilt_threshold_rad.is_some() {
                    c.spin_tilt_threshold_rad = Some(t);
                }
                self.rebuild(c, m)?;
                self.spin_threshold_rad = t;
                return Ok(());
            }
            "guidance.hold_when_idle" => {
                self.config.hold_when_idle = as_bool(name, value)?;
                return Ok(());
            }
            "guidance.gain_set" => {
                let want = as_text(name, value)?;
                let Some((set_name, set)) = self.gain_sets.iter().find(|(n, _)| n == want) else {
                    let known: Vec<&str> = self.gain_sets.iter().map(|(n, _)| n.as_str()).collect();
                    return Err(ParamError::Refused(format!(
                        "`{name}` = {want:?}: the robot description has the gain sets {}",
                        known.join(", ")
                    )));
                };
                let (set_name, set) = (set_name.clone(), *set);
                c.k_f_m_per_ns = set.k_f_m_per_ns;
                c.k_tau_rad_per_nms = set.k_tau_rad_per_nms;
                c.deadband_force_n = set.deadband_force_n;
                c.deadband_torque_nm = set.deadband_torque_nm;
                let keep = AdmittanceGains {
                    mass_kg: m.mass_kg,
                    yaw_inertia_kgm2: m.yaw_inertia_kgm2,
                };
                self.rebuild(c, Mapping::of(&set, keep))?;
                self.gain_set = set_name;
                return Ok(());
            }
            "guidance.mapping" => {
                m.admittance = match as_text(name, value)? {
                    "linear" => false,
                    "admittance" => true,
                    other => {
                        return Err(ParamError::Refused(format!(
                            "`{name}` = {other:?}: expected linear or admittance"
                        )));
                    }
                }
            }
            "guidance.admittance.mass_kg" => {
                m.mass_kg = check_range(name, as_f64(name, value)?, 0.1, 1000.0)?
            }
            "guidance.admittance.yaw_inertia_kgm2" => {
                m.yaw_inertia_kgm2 = check_range(name, as_f64(name, value)?, 0.01, 1000.0)?
            }
            "estimator.mode" => {
                let mode = parse_mode(as_text(name, value)?).map_err(ParamError::Refused)?;
                for e in &mut self.estimators {
                    e.set_mode(mode);
                }
                return Ok(());
            }
            "estimator.k_a_n_per_m" => {
                let k = check_range(name, as_f64(name, value)?, 1.0, 10_000.0)?;
                // Validate on a copy first so both arms change or neither does.
                let mut probe = self.estimators[0].clone();
                probe.set_k_a(k).map_err(refused)?;
                for e in &mut self.estimators {
                    e.set_k_a(k).map_err(refused)?;
                }
                return Ok(());
            }
            _ => {
                let Some((s, j, field)) = self.stiff_joint(name) else {
                    return Err(ParamError::Unknown(name.to_owned()));
                };
                let e = &mut self.estimators[s];
                if field == "reference_rad" {
                    // The arm's rest angle (`impedance.<side>.<joint>.reference_rad` on the
                    // arm node): the deflection is measured from it.
                    let (lo, hi) = e
                        .joint_limits_rad(j)
                        .ok_or_else(|| ParamError::Unknown(name.to_owned()))?;
                    let q = check_range(name, as_f64(name, value)?, lo, hi)?;
                    let mut reference = e.reference_rad().to_vec();
                    reference[j] = q;
                    return e.set_reference_rad(&reference).map_err(refused);
                }
                let k = check_range(name, as_f64(name, value)?, 0.1, 1000.0)?;
                return e.set_stiffness(j, k).map_err(refused);
            }
        }
        self.rebuild(c, m)
    }
}

#[cfg(test)]
mod tests;

//! Force-guidance: the planar wrench a person applies to the arms, mapped to a base velocity
//! command (paper section II eq. 9 corrected, section III limits, section VI options).
//!
//! # Pipeline, once per control step
//!
//! 1. **Per arm**, an [`ArmGuidanceInput`] is checked: a `valid == false` flag, any non-finite
//!    value or an implausibly large value (a sensor or estimator fault, see
//!    [`GuidanceConfig::max_plausible_force_n`]) rejects that arm; it contributes nothing and
//!    [`ArmStatus::Rejected`] says why.
//! 2. **On-the-spot rotation** (paper section VI, option): an arm whose shoulder tilt exceeds
//!    [`GuidanceConfig::spin_tilt_threshold_rad`] ("lifted toward the ceiling, like a dancer")
//!    contributes only its shoulder-pan torque, as a pure yaw wrench. The torque is first
//!    divided by the hand's lever arm about the pan axis ([`ArmGuidanceInput::pan_lever_m`],
//!    at least [`MIN_SPIN_LEVER_M`]): the push the person feels, `f_t = τ_pan / r`, whatever
//!    the pose (a raised arm's lever is only 5–7 cm on IRL-1, where `k_τ τ_pan` gave
//!    0.04–0.06 rad/s for a 10 N push). The yaw wrench is `f_t · g_spin / k_τ`, so that the
//!    yaw rate settles at `g_spin f_t` ([`GuidanceConfig::spin_gain_radps_per_n`]). If any
//!    arm spins, the command is a pure rotation: translation is zero and the other (lowered)
//!    arms are ignored ([`ArmStatus::Overridden`]). Mixing a translation into a spin would put
//!    the ICR near the base centre, exactly what the turning-radius limit exists to avoid.
//!    Sign: `pan_torque_nm` is the external torque about `+z` of `{B}` (up), i.e. `k1 Δθ1`;
//!    pulling a raised arm clockwise around the robot (seen from above) is a negative torque
//!    and gives a negative (clockwise) yaw rate.
//! 3. **Sum**: the arms' planar wrenches `(f_Bx, f_By, τ_Bz)` are summed (section III). Both
//!    mappings below are linear, so summing wrenches equals summing per-arm commands.
//! 4. **Deadband** on the summed force magnitude and torque magnitude ([`DeadbandShape`]).
//! 5. **Mapping** ([`VelocityMapping`]):
//!    - linear, eq. 9 with the typo corrected (docs/DESIGN.md §4.5):
//!      `ẋ = k_f f_Bx`, `ẏ = k_f f_By`, `θ̇ = k_τ τ_Bz`;
//!    - admittance, per axis `M v̇ + D v = F`, discretised exactly for a force held over the
//!      step (zero-order hold): `v ← a v + (1 − a) F / D`, `a = exp(−D dt / M)`. Its steady
//!      state `v = F / D` equals the linear law when `D = 1 / k_f` (and `D_θ = 1 / k_τ`), see
//!      [`AdmittanceParams::matching_linear`]. Let go (the force, or the torque, zero after
//!      the deadband), an axis brakes with [`RELEASE_TIME_CONSTANT_S`] instead of coasting
//!      on `M / D`: letting go stops the robot.
//! 6. **Limits** ([`TwistLimits::apply`]), in this order: ICR zone; planar speed and yaw
//!    rate together, one factor for the whole twist (a command over either limit keeps its
//!    direction and its centre of rotation, the ICR the wheels steer to: clamping the yaw rate
//!    alone widened a turn the robot then could not make in a 1.2 m corridor); minimum
//!    turning radius. The admittance state is then set to the limited output
//!    (anti-windup: the virtual body moves exactly as commanded).
//!
//! # ICR zone (paper section III)
//!
//! The paper restricts the direction of travel to `(−45°, +45°)` (or its mirror backwards),
//! i.e. `|ẏ| < |ẋ|`, so that lateral motion never needs a wheel reorientation. It is enforced
//! here by clamping `|ẏ| ≤ r |ẋ|` with a ratio `r < 1` ([`DEFAULT_ICR_ZONE_RATIO`] = 0.9, a
//! direction of at most 42°), keeping `ẋ`: a pure sideways pull gives no motion at all, a
//! diagonal pull moves diagonally within the zone. Clamping (rather than rotating the velocity
//! onto the zone's edge) never increases the speed and never reverses `ẋ`.
//!
//! # Minimum turning radius (paper section VI, option)
//!
//! With `r_min > 0`, `|θ̇| ≤ v / r_min` where `v = sqrt(ẋ² + ẏ²)`, so the ICR is never closer
//! than `r_min` to the base centre. At standstill this allows no rotation: on-the-spot
//! rotation is only available through the raised-arm spin mode, which bypasses this limit.
//!
//! The output twist is always finite and within the limits, whatever the input.

use handguide_protocol::robot::{GuidanceParams, VelocityLimits};
use serde::{Deserialize, Serialize};

/// A planar base velocity in `{B}` (x forward, y left, z up): the type the whole stack uses to
/// command and report base motion.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Twist2 {
    /// Forward velocity `ẋ`.
    pub x_mps: f64,
    /// Leftward velocity `ẏ`.
    pub y_mps: f64,
    /// Yaw rate `θ̇`, positive counter-clockwise seen from above.
    pub yaw_radps: f64,
}

impl Twist2 {
    /// No motion.
    pub const ZERO: Twist2 = Twist2 {
        x_mps: 0.0,
        y_mps: 0.0,
        yaw_radps: 0.0,
    };

    /// A twist from its three components.
    pub const fn new(x_mps: f64, y_mps: f64, yaw_radps: f64) -> Self {
        Twist2 {
            x_mps,
            y_mps,
            yaw_radps,
        }
    }

    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.x_mps.is_finite() && self.y_mps.is_finite() && self.yaw_radps.is_finite()
    }

    /// Planar speed `sqrt(ẋ² + ẏ²)`, computed without intermediate overflow.
    pub fn linear_speed_mps(&self) -> f64 {
        scaled_hypot(self.x_mps, self.y_mps)
    }

    /// Whether this is a rotation on the spot: a nonzero yaw rate and a translation below
    /// [`ROTATION_IN_PLACE_MAX_SPEED_MPS`]. A source that governs turns by the minimum
    /// turning radius never emits one (the radius limit takes a zero translation's yaw to
    /// zero), so a command of this shape is deliberate: the spin gesture or a stick turned
    /// with the translation stick released (docs/PROTOCOL.md, "Rotation on the spot").
    pub fn is_rotation_in_place(&self) -> bool {
        self.is_finite()
            && self.yaw_radps != 0.0
            && self.linear_speed_mps() < ROTATION_IN_PLACE_MAX_SPEED_MPS
    }

    /// Every component multiplied by `k`.
    pub fn scaled(self, k: f64) -> Self {
        Twist2::new(self.x_mps * k, self.y_mps * k, self.yaw_radps * k)
    }
}

/// The planar part of a wrench applied to the base, in `{B}` (paper eq. 8: `f_Bx`, `f_By`,
/// `τ_Bz`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PlanarWrench {
    /// Force along x of `{B}`.
    pub fx_n: f64,
    /// Force along y of `{B}`.
    pub fy_n: f64,
    /// Torque about z of `{B}` (up), about the base origin.
    pub tau_z_nm: f64,
}

impl PlanarWrench {
    /// No wrench.
    pub const ZERO: PlanarWrench = PlanarWrench {
        fx_n: 0.0,
        fy_n: 0.0,
        tau_z_nm: 0.0,
    };

    /// A wrench from its three components.
    pub const fn new(fx_n: f64, fy_n: f64, tau_z_nm: f64) -> Self {
        PlanarWrench {
            fx_n,
            fy_n,
            tau_z_nm,
        }
    }

    /// Whether every component is finite.
    pub fn is_finite(&self) -> bool {
        self.fx_n.is_finite() && self.fy_n.is_finite() && self.tau_z_nm.is_finite()
    }

    /// Planar force magnitude.
    pub fn force_n(&self) -> f64 {
        scaled_hypot(self.fx_n, self.fy_n)
    }

    fn add(self, o: PlanarWrench) -> PlanarWrench {
        PlanarWrench::new(
            self.fx_n + o.fx_n,
            self.fy_n + o.fy_n,
            self.tau_z_nm + o.tau_z_nm,
        )
    }
}

/// What one arm's force estimator hands to guidance for one step.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ArmGuidanceInput {
    /// The estimated wrench the person applies, moved to `{B}` (eq. 8).
    pub wrench: PlanarWrench,
    /// Shoulder tilt joint angle (paper θ2; IRL-1: positive raises the arm).
    pub shoulder_tilt_rad: f64,
    /// External torque about the shoulder pan axis (`+z` up), `k1 Δθ1`: negative when the
    /// hand is pulled clockwise around the robot seen from above.
    pub pan_torque_nm: f64,
    /// The hand's distance from the pan axis (the lever arm of a push around it).
    pub pan_lever_m: f64,
    /// The hand's lateral position in `{B}` (`y` of `r_BH`), the lever of its forward pull
    /// in the wrench's torque: one-handed guiding takes that share out (see
    /// [`GuidanceConfig::one_hand_ratio`]). 0 leaves the torque as it is.
    pub hand_y_m: f64,
    /// The estimator's own verdict: `false` for a stale or faulted estimate.
    pub valid: bool,
}

impl ArmGuidanceInput {
    /// A valid input.
    pub const fn new(
        wrench: PlanarWrench,
        shoulder_tilt_rad: f64,
        pan_torque_nm: f64,
        pan_lever_m: f64,
    ) -> Self {
        ArmGuidanceInput {
            wrench,
            shoulder_tilt_rad,
            pan_torque_nm,
            pan_lever_m,
            hand_y_m: 0.0,
            valid: true,
        }
    }

    /// The same input with the hand's lateral position in `{B}`.
    pub const fn with_hand_y_m(self, hand_y_m: f64) -> Self {
        ArmGuidanceInput { hand_y_m, ..self }
    }

    /// An arm that contributes nothing (no estimate this step).
    pub const INVALID: ArmGuidanceInput = ArmGuidanceInput {
        wrench: PlanarWrench::ZERO,
        shoulder_tilt_rad: 0.0,
        pan_torque_nm: 0.0,
        pan_lever_m: 0.0,
        hand_y_m: 0.0,
        valid: false,
    };
}

/// Why an arm's input was not used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum RejectReason {
    /// The input's `valid` flag was false.
    NotValid,
    /// A value was NaN or infinite.
    NonFinite,
    /// A force or torque exceeded the plausibility bound.
    Implausible,
}

/// What became of one arm's input this step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ArmStatus {
    /// Its wrench was used.
    Guiding,
    /// Its shoulder is raised above the threshold: its pan torque commands pure rotation.
    Spinning,
    /// It was valid but ignored because another arm commands on-the-spot rotation.
    Overridden,
    /// It contributed nothing.
    Rejected(RejectReason),
}

/// Shape of the deadband applied to the summed force magnitude and torque magnitude.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum DeadbandShape {
    /// Below the deadband the value is zero, above it passes unchanged (eq. 9 holds exactly
    /// above the deadband; a step of `k_f · deadband` at the edge).
    #[default]
    Hard,
    /// The magnitude is reduced by the deadband, keeping the direction: continuous, but the
    /// gain above the deadband is `k_f (|f| − deadband) / |f|`.
    Continuous,
}

/// Mass-damper (admittance) parameters, per axis `M v̇ + D v = F`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AdmittanceParams {
    /// Virtual mass `M` for both linear axes.
    pub mass_kg: f64,
    /// Linear damping `D`; steady state `v = F / D`.
    pub damping_ns_per_m: f64,
    /// Virtual yaw inertia `I`.
    pub yaw_inertia_kgm2: f64,
    /// Yaw damping `D_θ`; steady state `θ̇ = τ / D_θ`.
    pub yaw_damping_nms_per_rad: f64,
    /// Time constant of an axis once nobody pulls on it (its force or torque within the
    /// deadband): the virtual body brakes instead of coasting on its own time constant
    /// (`M / D`, about a second), so letting go stops the robot as the linear law does.
    pub release_time_constant_s: f64,
}

/// [`AdmittanceParams::release_time_constant_s`] of [`AdmittanceParams::matching_linear`]:
/// 0.3 s, so letting go at 0.45 m/s commands 0.016 m/s after 1 s (IRL-1 stops 0.20 m after
/// letting go, against 0.14 m with the linear law and 0.57 m coasting on `M k_f` = 1.2 s).
/// Shorter (0.1 s) brakes so hard that a slow walker's pull, dipping into the deadband,
/// sets off a brake-and-pull cycle (docs/SCENARIOS.md, "Tuning").
pub const RELEASE_TIME_CONSTANT_S: f64 = 0.3;

impl AdmittanceParams {
    /// Parameters whose steady state is the linear law: `D = 1 / k_f`, `D_θ = 1 / k_τ`. The
    /// time constants are `M k_f` and `I k_τ`.
    pub fn matching_linear(
        mass_kg: f64,
        yaw_inertia_kgm2: f64,
        k_f_m_per_ns: f64,
        k_tau_rad_per_nms: f64,
    ) -> Result<Self, GuidanceConfigError> {
        positive("k_f_m_per_ns", k_f_m_per_ns)?;
        positive("k_tau_rad_per_nms", k_tau_rad_per_nms)?;
        let p = AdmittanceParams {
            mass_kg,
            damping_ns_per_m: 1.0 / k_f_m_per_ns,
            yaw_inertia_kgm2,
            yaw_damping_nms_per_rad: 1.0 / k_tau_rad_per_nms,
            release_time_constant_s: RELEASE_TIME_CONSTANT_S,
        };
        p.validate()?;
        Ok(p)
    }

    fn validate(&self) -> Result<(), GuidanceConfigError> {
        positive("admittance.mass_kg", self.mass_kg)?;
        positive("admittance.damping_ns_per_m", self.damping_ns_per_m)?;
        positive("admittance.yaw_inertia_kgm2", self.yaw_inertia_kgm2)?;
        positive(
            "admittance.yaw_damping_nms_per_rad",
            self.yaw_damping_nms_per_rad,
        )?;
        positive(
            "admittance.release_time_constant_s",
            self.release_time_constant_s,
        )
    }
}

/// How the summed wrench becomes a velocity.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub enum VelocityMapping {
    /// Eq. 9 corrected: `ẋ = k_f f_Bx`, `ẏ = k_f f_By`, `θ̇ = k_τ τ_Bz` (stateless).
    #[default]
    Linear,
    /// The mass-damper model of the paper's reference \[12\] (stateful).
    Admittance(AdmittanceParams),
}

/// Default `r` of the ICR zone `|ẏ| ≤ r |ẋ|` (a travel direction within ±42°).
pub const DEFAULT_ICR_ZONE_RATIO: f64 = 0.9;
/// Default plausibility bound on one arm's force: far beyond what a person pulls on a
/// compliant arm, far below where arithmetic could overflow.
pub const DEFAULT_MAX_PLAUSIBLE_FORCE_N: f64 = 500.0;
/// Default plausibility bound on one arm's torques.
pub const DEFAULT_MAX_PLAUSIBLE_TORQUE_NM: f64 = 500.0;

/// Translation below which a command with a yaw rate is a rotation on the spot
/// ([`Twist2::is_rotation_in_place`]), 1 mm/s: far below anything a wheel module resolves.
pub const ROTATION_IN_PLACE_MAX_SPEED_MPS: f64 = 1e-3;

/// Limits applied to a base velocity command. Shared with any other command source (a
/// gamepad) so every path obeys the same envelope.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TwistLimits {
    /// Planar speed limit (the direction is kept when scaling).
    pub max_linear_mps: f64,
    /// Yaw rate limit.
    pub max_angular_radps: f64,
    /// ICR zone `|ẏ| ≤ r |ẋ|` with `r` in `[0, 1)`; `None` disables.
    pub icr_zone_ratio: Option<f64>,
    /// Minimum turning radius: `|θ̇| ≤ v / r_min`; `None` disables.
    pub min_turning_radius_m: Option<f64>,
}

/// Which limits acted on a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct LimitFlags {
    /// The input twist was not finite and was replaced by zero.
    pub non_finite: bool,
    /// `|ẏ|` was clamped into the ICR zone.
    pub icr_zone: bool,
    /// The planar speed was scaled down.
    pub linear_speed: bool,
    /// The yaw rate was clamped to its limit.
    pub angular_speed: bool,
    /// The yaw rate was clamped by the minimum turning radius.
    pub turning_radius: bool,
}

impl LimitFlags {
    /// Whether any limit acted.
    pub fn any(&self) -> bool {
        self.non_finite
            || self.icr_zone
            || self.linear_speed
            || self.angular_speed
            || self.turning_radius
    }
}

impl TwistLimits {
    /// The paper's envelope from the robot description: speed limits, the ICR zone at
    /// [`DEFAULT_ICR_ZONE_RATIO`] and the description's minimum turning radius (0 disables).
    pub fn from_description(
        limits: &VelocityLimits,
        params: &GuidanceParams,
    ) -> Result<Self, GuidanceConfigError> {
        let l = TwistLimits {
            max_linear_mps: limits.max_linear_mps,
            max_angular_radps: limits.max_angular_radps,
            icr_zone_ratio: Some(DEFAULT_ICR_ZONE_RATIO),
            min_turning_radius_m: (params.min_turning_radius_m > 0.0)
                .then_some(params.min_turning_radius_m),
        };
        l.validate()?;
        Ok(l)
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), GuidanceConfigError> {
        positive("max_linear_mps", self.max_linear_mps)?;
        positive("max_angular_radps", self.max_angular_radps)?;
        if let Some(r) = self.icr_zone_ratio {
            finite("icr_zone_ratio", r)?;
            if !(0.0..1.0).contains(&r) {
                return Err(invalid(
                    "icr_zone_ratio",
                    format!("must be in [0, 1) so that |y_dot| < |x_dot|, is {r}"),
                ));
            }
        }
        if let Some(r) = self.min_turning_radius_m {
            positive("min_turning_radius_m", r)?;
        }
        Ok(())
    }

    /// Limits `twist`: non-finite → zero; ICR zone; planar speed (scaled, direction kept); yaw
    /// rate; minimum turning radius unless `spin` (a deliberate on-the-spot rotation). The
    /// result is finite and within every enabled limit.
    pub fn apply(&self, twist: Twist2, spin: bool) -> (Twist2, LimitFlags) {
        let mut flags = LimitFlags::default();
        if !twist.is_finite() {
            flags.non_finite = true;
            return (Twist2::ZERO, flags);
        }
        let mut t = twist;
        if let Some(r) = self.icr_zone_ratio {
            let y_max = r * t.x_mps.abs();
            if t.y_mps.abs() > y_max {
                t.y_mps = y_max.copysign(t.y_mps);
                flags.icr_zone = true;
            }
        }
        // Planar speed and yaw rate: one factor for the whole twist, so that a command over
        // either limit keeps its direction and its centre of rotation (its ICR, which the
        // wheels steer to): clamping the yaw rate alone would widen the turn the person
        // asked for, clamping the speed alone would tighten it.
        let v = t.linear_speed_mps();
        let w = t.yaw_radps.abs();
        let k_v = if v > self.max_linear_mps {
            self.max_linear_mps / v
        } else {
            1.0
        };
        let k_w = if w > self.max_angular_radps {
            self.max_angular_radps / w
        } else {
            1.0
        };
        let k = k_v.min(k_w);
        if k < 1.0 {
            t.x_mps *= k;
            t.y_mps *= k;
            t.yaw_radps *= k;
            flags.linear_speed = k_v < 1.0;
            flags.angular_speed = k_w < 1.0;
        }
        // The ratios can round a hair above a limit; clamp each part for the guarantee.
        t.x_mps = t.x_mps.clamp(-self.max_linear_mps, self.max_linear_mps);
        t.y_mps = t.y_mps.clamp(-self.max_linear_mps, self.max_linear_mps);
        if t.linear_speed_mps() > self.max_linear_mps {
            let k = self.max_linear_mps / t.linear_speed_mps();
            t.x_mps *= k;
            t.y_mps *= k;
        }
        if let Some(r) = self.icr_zone_ratio {
            let y_max = r * t.x_mps.abs();
            t.y_mps = t.y_mps.clamp(-y_max, y_max);
        }
        t.yaw_radps = t
            .yaw_radps
            .clamp(-self.max_angular_radps, self.max_angular_radps);
        if let (Some(r_min), false) = (self.min_turning_radius_m, spin) {
            let w_max = t.linear_speed_mps() / r_min;
            if t.yaw_radps.abs() > w_max {
                t.yaw_radps = w_max.copysign(t.yaw_radps);
                flags.turning_radius = true;
            }
        }
        (t, flags)
    }

    /// The limits as the base applies them to a command from any source: a rotation on the
    /// spot ([`Twist2::is_rotation_in_place`]) is deliberate, so the minimum turning radius
    /// does not apply to it and its residual translation is zeroed; every other command is
    /// governed by the radius limit. The other limits apply to both.
    pub fn apply_command(&self, twist: Twist2) -> (Twist2, LimitFlags) {
        if twist.is_rotation_in_place() {
            self.apply(Twist2::new(0.0, 0.0, twist.yaw_radps), true)
        } else {
            self.apply(twist, false)
        }
    }
}

/// Everything guidance needs, settable at run time (through [`Guidance::set_config`] and the
/// narrower setters, all validated).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GuidanceConfig {
    /// Force to linear velocity gain `k_f` (linear mapping).
    pub k_f_m_per_ns: f64,
    /// Torque to yaw rate gain `k_τ` (linear mapping; Table II's `k_r`).
    pub k_tau_rad_per_nms: f64,
    /// Summed force magnitudes at or below this are ignored.
    pub deadband_force_n: f64,
    /// Summed torque magnitudes at or below this are ignored.
    pub deadband_torque_nm: f64,
    /// Hard or continuous deadband.
    pub deadband_shape: DeadbandShape,
    /// Linear law or admittance.
    pub mapping: VelocityMapping,
    /// Output envelope.
    pub limits: TwistLimits,
    /// Shoulder tilt above which an arm commands on-the-spot rotation; `None` disables.
    pub spin_tilt_threshold_rad: Option<f64>,
    /// Yaw rate of on-the-spot rotation per newton pushed around the pan axis, `g_spin`.
    pub spin_gain_radps_per_n: f64,
    /// One-handed guiding (0 disables): while the weaker guiding arm's planar force is below
    /// this fraction of the stronger's, the stronger arm's torque loses the share its forward
    /// pull has through the hand's lateral offset (`+y_H f_x` for `f_x > 0`), fully with the
    /// other hand at 0 N and not at all from the fraction up, linearly between. A forward
    /// pull on one gripper then turns the robot by its lateral component as a leash at the
    /// hand would, instead of yawing it away from the held side; a backward one keeps the
    /// full moment, which turns it towards the held side. A forward pull's lateral force, too,
    /// moves the robot sideways only by [`ONE_HAND_CRAB_SHARE`] (weighted by the pull's
    /// forward share, blended as the torque); the rest only turns it. A ratio, not a force:
    /// two hands letting go together stay two hands.
    pub one_hand_ratio: f64,
    /// An arm whose force magnitude exceeds this is rejected as faulty.
    pub max_plausible_force_n: f64,
    /// An arm whose `|τ_Bz|` or `|τ_pan|` exceeds this is rejected as faulty.
    pub max_plausible_torque_nm: f64,
}

impl GuidanceConfig {
    /// The configuration of the robot description's gains: hard deadband, ICR zone on, the
    /// description's mapping (the admittance when it has one, else the linear law),
    /// minimum turning radius and spin mode as it says.
    pub fn from_description(
        params: &GuidanceParams,
        limits: &VelocityLimits,
    ) -> Result<Self, GuidanceConfigError> {
        let mapping = match params.admittance {
            Some(a) => VelocityMapping::Admittance(AdmittanceParams::matching_linear(
                a.mass_kg,
                a.yaw_inertia_kgm2,
                params.k_f_m_per_ns,
                params.k_tau_rad_per_nms,
            )?),
            None => VelocityMapping::Linear,
        };
        let c = GuidanceConfig {
            k_f_m_per_ns: params.k_f_m_per_ns,
            k_tau_rad_per_nms: params.k_tau_rad_per_nms,
            deadband_force_n: params.deadband_force_n,
            deadband_torque_nm: params.deadband_torque_nm,
            deadband_shape: DeadbandShape::Hard,
            mapping,
            limits: TwistLimits::from_description(limits, params)?,
            spin_tilt_threshold_rad: Some(params.spin_tilt_threshold_rad),
            spin_gain_radps_per_n: params.spin_gain_radps_per_n,
            one_hand_ratio: params.one_hand_ratio,
            max_plausible_force_n: DEFAULT_MAX_PLAUSIBLE_FORCE_N,
            max_plausible_torque_nm: DEFAULT_MAX_PLAUSIBLE_TORQUE_NM,
        };
        c.validate()?;
        Ok(c)
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), GuidanceConfigError> {
        non_negative("k_f_m_per_ns", self.k_f_m_per_ns)?;
        non_negative("k_tau_rad_per_nms", self.k_tau_rad_per_nms)?;
        non_negative("deadband_force_n", self.deadband_force_n)?;
        non_negative("deadband_torque_nm", self.deadband_torque_nm)?;
        if let VelocityMapping::Admittance(p) = &self.mapping {
            p.validate()?;
        }
        self.limits.validate()?;
        if let Some(t) = self.spin_tilt_threshold_rad {
            finite("spin_tilt_threshold_rad", t)?;
        }
        non_negative("spin_gain_radps_per_n", self.spin_gain_radps_per_n)?;
        if !(self.one_hand_ratio.is_finite() && (0.0..=1.0).contains(&self.one_hand_ratio)) {
            return Err(GuidanceConfigError::Invalid {
                field: "one_hand_ratio",
                reason: format!("must be in [0, 1], is {}", self.one_hand_ratio),
            });
        }
        positive("max_plausible_force_n", self.max_plausible_force_n)?;
        positive("max_plausible_torque_nm", self.max_plausible_torque_nm)?;
        Ok(())
    }
}

/// A guidance configuration value that cannot be right.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GuidanceConfigError {
    /// The named field is invalid.
    #[error("guidance parameter `{field}` {reason}")]
    Invalid {
        /// Field name.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
}

fn invalid(field: &'static str, reason: String) -> GuidanceConfigError {
    GuidanceConfigError::Invalid { field, reason }
}

fn finite(field: &'static str, v: f64) -> Result<(), GuidanceConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(invalid(field, format!("must be finite, is {v}")))
    }
}

fn positive(field: &'static str, v: f64) -> Result<(), GuidanceConfigError> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(invalid(field, format!("must be > 0, is {v}")))
    }
}

fn non_negative(field: &'static str, v: f64) -> Result<(), GuidanceConfigError> {
    finite(field, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(invalid(field, format!("must be >= 0, is {v}")))
    }
}

/// The result of one guidance step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GuidanceOutput {
    /// The base velocity command: always finite and within [`GuidanceConfig::limits`].
    pub twist: Twist2,
    /// What became of each arm's input, in the order given (left, right).
    pub arms: [ArmStatus; 2],
    /// On-the-spot rotation is being commanded.
    pub spin: bool,
    /// Which limits acted.
    pub limited: LimitFlags,
    /// The admittance mapping got a non-finite or non-positive `dt_s` and held its state.
    pub dt_rejected: bool,
}

/// The force-to-velocity mapper. Holds the configuration and, for the admittance mapping, the
/// virtual body's velocity.
#[derive(Debug, Clone, PartialEq)]
pub struct Guidance {
    config: GuidanceConfig,
    velocity: Twist2,
}

impl Guidance {
    /// A mapper at rest with a validated configuration.
    pub fn new(config: GuidanceConfig) -> Result<Self, GuidanceConfigError> {
        config.validate()?;
        Ok(Guidance {
            config,
            velocity: Twist2::ZERO,
        })
    }

    /// [`GuidanceConfig::from_description`] then [`Guidance::new`].
    pub fn from_description(
        params: &GuidanceParams,
        limits: &VelocityLimits,
    ) -> Result<Self, GuidanceConfigError> {
        Self::new(GuidanceConfig::from_description(params, limits)?)
    }

    /// The configuration in force.
    pub fn config(&self) -> &GuidanceConfig {
        &self.config
    }

    /// Replaces the configuration if it is valid; on error the old one stays. The admittance
    /// state is re-limited to the new envelope.
    pub fn set_config(&mut self, config: GuidanceConfig) -> Result<(), GuidanceConfigError> {
        config.validate()?;
        self.config = config;
        self.velocity = config.limits.apply(self.velocity, false).0;
        Ok(())
    }

    /// Sets `k_f` and `k_τ` (validated).
    pub fn set_gains(
        &mut self,
        k_f_m_per_ns: f64,
        k_tau_rad_per_nms: f64,
    ) -> Result<(), GuidanceConfigError> {
        self.set_config(GuidanceConfig {
            k_f_m_per_ns,
            k_tau_rad_per_nms,
            ..self.config
        })
    }

    /// Sets the output envelope (validated).
    pub fn set_limits(&mut self, limits: TwistLimits) -> Result<(), GuidanceConfigError> {
        self.set_config(GuidanceConfig {
            limits,
            ..self.config
        })
    }

    /// Sets the mapping (validated); switching mapping does not reset the virtual velocity.
    pub fn set_mapping(&mut self, mapping: VelocityMapping) -> Result<(), GuidanceConfigError> {
        self.set_config(GuidanceConfig {
            mapping,
            ..self.config
        })
    }

    /// Enables or disables on-the-spot rotation (validated).
    pub fn set_spin_tilt_threshold(
        &mut self,
        threshold_rad: Option<f64>,
    ) -> Result<(), GuidanceConfigError> {
        self.set_config(GuidanceConfig {
            spin_tilt_threshold_rad: threshold_rad,
            ..self.config
        })
    }

    /// Brings the admittance's virtual body to rest.
    pub fn reset(&mut self) {
        self.velocity = Twist2::ZERO;
    }

    /// One step: arms `[left, right]` to a limited base velocity. `dt_s` is only used by the
    /// admittance mapping.
    pub fn step(&mut self, arms: &[ArmGuidanceInput; 2], dt_s: f64) -> GuidanceOutput {
        let c = &self.config;
        let mut status = arms.map(|a| classify(&a, c));
        let spin = status.contains(&ArmStatus::Spinning);
        let mut sum = PlanarWrench::ZERO;
        let one_hand = if spin {
            None
        } else {
            one_hand_correction(arms, &status, c.one_hand_ratio)
        };
        for (i, (arm, st)) in arms.iter().zip(status.iter_mut()).enumerate() {
            match *st {
                ArmStatus::Spinning => {
                    sum = sum.add(PlanarWrench::new(0.0, 0.0, spin_torque_nm(arm, c)))
                }
                ArmStatus::Guiding if spin => *st = ArmStatus::Overridden,
                ArmStatus::Guiding => {
                    sum = sum.add(arm.wrench);
                    if let Some((strong, correction)) = one_hand
                        && strong == i
                    {
                        sum = sum.add(correction);
                    }
                }
                _ => {}
            }
        }
        let wrench = deadband(
            sum,
            c.deadband_force_n,
            c.deadband_torque_nm,
            c.deadband_shape,
        );
        let mut dt_rejected = false;
        let raw = match c.mapping {
            VelocityMapping::Linear => linear_law(&wrench, c.k_f_m_per_ns, c.k_tau_rad_per_nms),
            VelocityMapping::Admittance(p) => {
                let dt = if dt_s.is_finite() && dt_s > 0.0 {
                    dt_s
                } else {
                    dt_rejected = true;
                    0.0
                };
                let from = if spin {
                    Twist2::new(0.0, 0.0, self.velocity.yaw_radps)
                } else {
                    self.velocity
                };
                admittance_step(&p, from, &wrench, dt)
            }
        };
        let raw = if spin {
            Twist2::new(0.0, 0.0, raw.yaw_radps)
        } else {
            raw
        };
        let (twist, limited) = c.limits.apply(raw, spin);
        self.velocity = twist;
        GuidanceOutput {
            twist,
            arms: status,
            spin,
            limited,
            dt_rejected,
        }
    }
}

/// The furthest from the base's centre line a hand's lateral position is taken as a lever
/// for one-handed guiding.
pub const MAX_HAND_OFFSET_M: f64 = 2.0;

/// The share of a one-handed forward pull's lateral force that moves the robot sideways
/// ([`GuidanceConfig::one_hand_ratio`]): the rest of it only turns the robot, through its
/// moment, as a leash at the hand would. Half: measured over the study's worlds with every
/// participant holding one hand (docs/DESIGN.md §4.7); the full lateral force made the
/// robot crab and wobble through a narrow door, none of it made it swing wide.
pub const ONE_HAND_CRAB_SHARE: f64 = 0.5;

/// One-handed guiding ([`GuidanceConfig::one_hand_ratio`]): the arm pulling harder and the
/// wrench to add to its own, with `α = |f_weak| / (ratio |f_strong|)` clamped to `[0, 1]`
/// (an arm not guiding counts as 0 N) and `w = max(f_x, 0) / |f|` the pull's forward share:
/// the torque `(1 − α) y_H max(f_x, 0)` and the lateral force
/// `−(1 − α) (1 − ONE_HAND_CRAB_SHARE) w f_y`. `None` when disabled or nobody pulls.
fn one_hand_correction(
    arms: &[ArmGuidanceInput; 2],
    status: &[ArmStatus; 2],
    one_hand_ratio: f64,
) -> Option<(usize, PlanarWrench)> {
    if one_hand_ratio <= 0.0 {
        return None;
    }
    let force = |i: usize| {
        if status[i] == ArmStatus::Guiding {
            arms[i].wrench.fx_n.hypot(arms[i].wrench.fy_n)
        } else {
            0.0
        }
    };
    let (f0, f1) = (force(0), force(1));
    let (strong, strong_n, weak_n) = if f0 >= f1 { (0, f0, f1) } else { (1, f1, f0) };
    if status[strong] != ArmStatus::Guiding || strong_n <= 0.0 {
        return None;
    }
    let arm = &arms[strong];
    // A hand further out than any arm reaches is a fault, not a lever: no correction.
    if arm.hand_y_m.is_nan() || arm.hand_y_m.abs() > MAX_HAND_OFFSET_M {
        return None;
    }
    let alpha = (weak_n / (one_hand_ratio * strong_n)).clamp(0.0, 1.0);
    // Only a forward pull loses its share: pulled back, the hand keeps the cart's moment,
    // which turns the robot towards the held side (how a person turns it towards the hand
    // they hold, the inside of the turn; docs/DESIGN.md §4.7).
    let forward_n = arm.wrench.fx_n.max(0.0);
    let tau_nm = (1.0 - alpha) * arm.hand_y_m * forward_n;
    // A forward pull's lateral part mostly turns the robot (above); backward, it keeps its
    // full sideways share, as the moment does.
    let fy_n =
        -(1.0 - alpha) * (1.0 - ONE_HAND_CRAB_SHARE) * (forward_n / strong_n) * arm.wrench.fy_n;
    let correction = PlanarWrench::new(0.0, fy_n, tau_nm);
    correction.is_finite().then_some((strong, correction))
}

/// The smallest lever arm a raised arm's pan torque is divided by: a hand closer to the pan
/// axis than this (arm straight up) spins the robot more slowly, not without bound.
pub const MIN_SPIN_LEVER_M: f64 = 0.04;

/// The yaw wrench of a spinning arm: its push around the pan axis, `τ_pan / r`, scaled so the
/// mapping's steady state `k_τ τ` is `g_spin τ_pan / r` (zero when `k_τ` is).
fn spin_torque_nm(arm: &ArmGuidanceInput, c: &GuidanceConfig) -> f64 {
    if c.k_tau_rad_per_nms > 0.0 && arm.pan_lever_m.is_finite() {
        let push_n = arm.pan_torque_nm / arm.pan_lever_m.max(MIN_SPIN_LEVER_M);
        push_n * c.spin_gain_radps_per_n / c.k_tau_rad_per_nms
    } else {
        0.0
    }
}

/// Decides how one arm's input is used (before the spin override).
fn classify(a: &ArmGuidanceInput, c: &GuidanceConfig) -> ArmStatus {
    if !a.valid {
        return ArmStatus::Rejected(RejectReason::NotValid);
    }
    if !(a.wrench.is_finite()
        && a.shoulder_tilt_rad.is_finite()
        && a.pan_torque_nm.is_finite()
        && a.pan_lever_m.is_finite())
    {
        return ArmStatus::Rejected(RejectReason::NonFinite);
    }
    if a.wrench.force_n() > c.max_plausible_force_n
        || a.wrench.tau_z_nm.abs() > c.max_plausible_torque_nm
        || a.pan_torque_nm.abs() > c.max_plausible_torque_nm
    {
        return ArmStatus::Rejected(RejectReason::Implausible);
    }
    match c.spin_tilt_threshold_rad {
        Some(t) if a.shoulder_tilt_rad > t => ArmStatus::Spinning,
        _ => ArmStatus::Guiding,
    }
}

/// Eq. 9 corrected (docs/DESIGN.md §4.5): `ẋ = k_f f_Bx`, `ẏ = k_f f_By`, `θ̇ = k_τ τ_Bz`.
pub fn linear_law(w: &PlanarWrench, k_f_m_per_ns: f64, k_tau_rad_per_nms: f64) -> Twist2 {
    Twist2::new(
        k_f_m_per_ns * w.fx_n,
        k_f_m_per_ns * w.fy_n,
        k_tau_rad_per_nms * w.tau_z_nm,
    )
}

/// One exact (zero-order-hold) step of `M v̇ + D v = F` per axis:
/// `v(t+dt) = a v(t) + (1 − a) F / D` with `a = exp(−D dt / M)`; an axis with nothing to
/// map (the planar force, or the torque, zero after the deadband) is released and decays
/// with `a = exp(−dt / τ_r)`, `τ_r` = [`AdmittanceParams::release_time_constant_s`] (when
/// shorter than `M / D`).
pub fn admittance_step(
    p: &AdmittanceParams,
    velocity: Twist2,
    w: &PlanarWrench,
    dt_s: f64,
) -> Twist2 {
    let axis = |v: f64, f: f64, m: f64, d: f64, released: bool| {
        // Released (nothing left after the deadband): brake towards rest.
        let tau_s = if released {
            p.release_time_constant_s.min(m / d)
        } else {
            m / d
        };
        let a = (-dt_s / tau_s).exp();
        a * v + (1.0 - a) * (f / d)
    };
    let force_released = w.fx_n == 0.0 && w.fy_n == 0.0;
    let (m, d) = (p.mass_kg, p.damping_ns_per_m);
    Twist2::new(
        axis(velocity.x_mps, w.fx_n, m, d, force_released),
        axis(velocity.y_mps, w.fy_n, m, d, force_released),
        axis(
            velocity.yaw_radps,
            w.tau_z_nm,
            p.yaw_inertia_kgm2,
            p.yaw_damping_nms_per_rad,
            w.tau_z_nm == 0.0,
        ),
    )
}

/// Deadband on the force magnitude (direction kept) and on the torque magnitude.
pub fn deadband(
    w: PlanarWrench,
    force_n: f64,
    torque_nm: f64,
    shape: DeadbandShape,
) -> PlanarWrench {
    let f = w.force_n();
    let kf = band_gain(f, force_n, shape);
    let kt = band_gain(w.tau_z_nm.abs(), torque_nm, shape);
    PlanarWrench::new(w.fx_n * kf, w.fy_n * kf, w.tau_z_nm * kt)
}

/// The factor applied to a magnitude `m` by a deadband of width `band`.
fn band_gain(m: f64, band: f64, shape: DeadbandShape) -> f64 {
    if m <= band || m == 0.0 {
        0.0
    } else {
        match shape {
            DeadbandShape::Hard => 1.0,
            DeadbandShape::Continuous => (m - band) / m,
        }
    }
}

/// `sqrt(a² + b²)` without overflow for finite inputs near `f64::MAX`.
fn scaled_hypot(a: f64, b: f64) -> f64 {
    let m = a.abs().max(b.abs());
    if m == 0.0 || !m.is_finite() {
        return m;
    }
    m * (a / m).hypot(b / m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use handguide_protocol::robot::RobotDescription;
    use proptest::prelude::*;

    /// IRL-1 with the paper's gain set (Table II, the linear law of eq. 9).
    fn irl1() -> Guidance {
        let d = RobotDescription::irl1();
        let paper = d.gain_set("paper").unwrap();
        Guidance::from_description(&d.guidance.with_gains(&paper), &d.limits).unwrap()
    }

    #[test]
    fn the_descriptions_default_gains_are_an_admittance_with_their_steady_state() {
        let d = RobotDescription::irl1();
        let a = d.guidance.admittance.unwrap();
        let (kf, kt) = (d.guidance.k_f_m_per_ns, d.guidance.k_tau_rad_per_nms);
        let mut g = Guidance::from_description(&d.guidance, &d.limits).unwrap();
        // Without the turning-radius limit, so that the yaw follows its own law.
        let limits = TwistLimits {
            min_turning_radius_m: None,
            ..g.config().limits
        };
        g.set_limits(limits).unwrap();
        // 4 N forward and 1 N·m held: after one step the virtual body has covered
        // 1 − exp(−dt / (M k_f)) of the way to k_f F (and the same in yaw).
        let held = [arm(4.0, 0.0, 1.0), ArmGuidanceInput::INVALID];
        let out = g.step(&held, 0.01);
        let want_x = 4.0 * kf * (1.0 - (-0.01 / (a.mass_kg * kf)).exp());
        let want_w = 1.0 * kt * (1.0 - (-0.01 / (a.yaw_inertia_kgm2 * kt)).exp());
        assert!(close(out.twist.x_mps, want_x), "{out:?}");
        assert!(close(out.twist.yaw_radps, want_w), "{out:?}");
        // Held for 20 time constants: the linear law (within exp(−20)).
        for _ in 0..(20.0 * a.mass_kg * kf / 0.01) as usize {
            g.step(&held, 0.01);
        }
        let out = g.step(&held, 0.01);
        assert!(
            (out.twist.x_mps - 4.0 * kf).abs() < 1e-8 * 4.0 * kf,
            "{out:?}"
        );
        assert!((out.twist.yaw_radps - kt).abs() < 1e-8, "{out:?}");
    }

    fn arm(fx: f64, fy: f64, tau: f64) -> ArmGuidanceInput {
        ArmGuidanceInput::new(PlanarWrench::new(fx, fy, tau), 0.0, 0.0, 0.3)
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    /// A hand at IRL-1's left gripper (0.4 m ahead, 0.22 m left of the centre) pulling
    /// `(fx, fy)`: its planar wrench `(fx, fy, x fy − y fx)` and its lateral position.
    fn left_hand(fx: f64, fy: f64) -> ArmGuidanceInput {
        let (x, y) = (0.4, 0.22);
        ArmGuidanceInput::new(PlanarWrench::new(fx, fy, x * fy - y * fx), 0.0, 0.0, 0.3)
            .with_hand_y_m(y)
    }

    /// Right gripper, mirrored.
    fn right_hand(fx: f64, fy: f64) -> ArmGuidanceInput {
        let (x, y) = (0.4, -0.22);
        ArmGuidanceInput::new(PlanarWrench::new(fx, fy, x * fy - y * fx), 0.0, 0.0, 0.3)
            .with_hand_y_m(y)
    }

    #[test]
    fn a_pull_on_one_gripper_turns_the_robot_by_its_lateral_part_as_a_leash_would() {
        let mut g = irl1();
        let limits = TwistLimits {
            min_turning_radius_m: None,
            ..g.config().limits
        };
        g.set_limits(limits).unwrap();
        let kt = g.config().k_tau_rad_per_nms;
        assert_eq!(g.config().one_hand_ratio, 0.3, "the description's default");
        // Straight ahead on the left gripper alone: straight ahead, no yaw away from the
        // held side (the full moment would be −0.22 m × 10 N).
        let out = g.step(&[left_hand(10.0, 0.0), ArmGuidanceInput::INVALID], 0.01);
        assert!(
            out.twist.x_mps > 0.0 && close(out.twist.yaw_radps, 0.0),
            "{out:?}"
        );
        // Ahead and to the left: it turns left by the lateral pull's lever, 0.4 m × 2 N, and
        // moves sideways by the lateral pull less the forward share (10 N of 10.2 N) of the
        // part that only turns it, half.
        let kf = g.config().k_f_m_per_ns;
        let out = g.step(&[left_hand(10.0, 2.0), ArmGuidanceInput::INVALID], 0.01);
        assert!(close(out.twist.yaw_radps, kt * 0.4 * 2.0), "{out:?}");
        let share = 1.0 - (1.0 - ONE_HAND_CRAB_SHARE) * 10.0 / 10.0f64.hypot(2.0);
        assert!(close(out.twist.y_mps, kf * 2.0 * share), "{out:?}");
        assert!(close(out.twist.x_mps, kf * 10.0), "{out:?}");
        // The right hand alone, mirrored; the other arm rejected counts as not pulling.
        let out = g.step(&[ArmGuidanceInput::INVALID, right_hand(10.0, -2.0)], 0.01);
        assert!(close(out.twist.yaw_radps, -kt * 0.4 * 2.0), "{out:?}");
        // Pulled back and inward, as a person turning the robot towards the held side does
        // (the inside of a turn): the full moment, which turns it that way, 0.4 m × 6 N +
        // 0.22 m × 8 N to the left (the leash's lateral part alone would be 0.4 m × 6 N). A
        // forward pull's share is what yaws the robot away from the held side; a backward
        // pull's turns it towards it, as the person means.
        let out = g.step(&[left_hand(-8.0, 6.0), ArmGuidanceInput::INVALID], 0.01);
        assert!(
            close(out.twist.yaw_radps, kt * (0.4 * 6.0 + 0.22 * 8.0)),
            "{out:?}"
        );
        // Its lateral part moves the robot sideways in full.
        assert!(close(out.twist.y_mps, kf * 6.0), "{out:?}");
        let out = g.step(&[ArmGuidanceInput::INVALID, right_hand(-8.0, -6.0)], 0.01);
        assert!(
            close(out.twist.yaw_radps, -kt * (0.4 * 6.0 + 0.22 * 8.0)),
            "{out:?}"
        );
        // The other hand joining in at 1.5 N (half of 30 % of 10 N): half the correction.
        let out = g.step(&[left_hand(10.0, 0.0), right_hand(1.5, 0.0)], 0.01);
        let full = -0.22 * 10.0 + 0.22 * 1.5;
        assert!(
            close(out.twist.yaw_radps, kt * (full + 0.5 * 0.22 * 10.0)),
            "{out:?}"
        );
        // The other hand from 30 % on: the paper's moment, untouched: a harder left pull
        // turns the robot right.
        let out = g.step(&[left_hand(10.0, 0.0), right_hand(4.0, 0.0)], 0.01);
        assert!(
            close(out.twist.yaw_radps, kt * (-0.22 * 10.0 + 0.22 * 4.0)),
            "{out:?}"
        );
        // Disabled (0): the full moment for one hand too.
        let mut c = *g.config();
        c.one_hand_ratio = 0.0;
        g.set_config(c).unwrap();
        let out = g.step(&[left_hand(10.0, 0.0), ArmGuidanceInput::INVALID], 0.01);
        assert!(close(out.twist.yaw_radps, kt * -2.2), "{out:?}");
        for bad in [-0.1, 1.5, f64::NAN] {
            c.one_hand_ratio = bad;
            assert!(g.set_config(c).is_err(), "{bad}");
        }
    }

    #[test]
    fn linear_law_is_diagonal_not_the_printed_typo() {
        let mut g = irl1();
        let out = g.step(&[arm(5.0, 0.0, 0.0), ArmGuidanceInput::INVALID], 0.01);
        // k_f = 0.03: 5 N forward is 0.15 m/s forward and nothing sideways.
        assert!(close(out.twist.x_mps, 0.15), "{out:?}");
        assert_eq!(out.twist.y_mps, 0.0);
        assert_eq!(out.twist.yaw_radps, 0.0);
        let t = linear_law(&PlanarWrench::new(1.0, 2.0, 3.0), 0.03, 0.08);
        assert!(close(t.x_mps, 0.03) && close(t.y_mps, 0.06) && close(t.yaw_radps, 0.24));
    }

    #[test]
    fn arms_are_summed_and_equal_pulls_go_straight() {
        let mut g = irl1();
        // Left arm at y = +0.3 pulled forward with 4 N: tau = -y F; right arm mirrors it.
        let out = g.step(&[arm(4.0, 0.0, -1.2), arm(4.0, 0.0, 1.2)], 0.01);
        assert!(close(out.twist.x_mps, 0.24));
        assert_eq!(out.twist.yaw_radps, 0.0);
        assert_eq!(out.arms, [ArmStatus::Guiding, ArmStatus::Guiding]);
        // One arm alone: forward and clockwise (docs/DESIGN.md §4.7).
        let out = g.step(&[arm(4.0, 0.0, -1.2), ArmGuidanceInput::INVALID], 0.01);
        assert!(out.twist.x_mps > 0.0 && out.twist.yaw_radps < 0.0);
    }

    #[test]
    fn deadband_hard_and_continuous() {
        let w = PlanarWrench::new(1.2, 0.9, 0.2); // |f| = 1.5 N: on the edge.
        assert_eq!(
            deadband(w, 1.5, 0.3, DeadbandShape::Hard),
            PlanarWrench::ZERO
        );
        let w = PlanarWrench::new(3.0, 4.0, -0.5);
        assert_eq!(deadband(w, 1.5, 0.3, DeadbandShape::Hard), w);
        let c = deadband(w, 1.5, 0.3, DeadbandShape::Continuous);
        assert!(close(c.force_n(), 3.5) && close(c.fx_n / c.fy_n, 0.75));
        assert!(close(c.tau_z_nm, -0.2));
    }

    #[test]
    fn speed_and_yaw_limits_scale_the_whole_twist_keeping_its_turn_centre() {
        let l = TwistLimits {
            max_linear_mps: 0.45,
            max_angular_radps: 0.5,
            icr_zone_ratio: None,
            min_turning_radius_m: None,
        };
        // Over the yaw limit (a 0.5 m turn at 1.2 m/s): the same turn, 0.5 rad/s.
        // Over the speed limit (a 2 m turn at 0.9 m/s): the same turn, 0.45 m/s.
        for (ask, k) in [
            (Twist2::new(1.2, 0.0, 2.4), 0.5 / 2.4),
            (Twist2::new(0.9, 0.0, 0.45), 0.5),
            (Twist2::new(0.3, 0.4, -1.0), 0.5),
        ] {
            let (got, flags) = l.apply(ask, false);
            assert!(close(got.x_mps, k * ask.x_mps), "{ask:?} → {got:?}");
            assert!(close(got.y_mps, k * ask.y_mps), "{ask:?} → {got:?}");
            assert!(close(got.yaw_radps, k * ask.yaw_radps), "{ask:?} → {got:?}");
            assert!(flags.linear_speed || flags.angular_speed);
            // The centre of rotation, (−ẏ, ẋ) / θ̇ from the base centre, is where it was.
            let icr = |t: Twist2| (-t.y_mps / t.yaw_radps, t.x_mps / t.yaw_radps);
            let (a, b) = (icr(ask), icr(got));
            assert!(close(a.0, b.0) && close(a.1, b.1), "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn speed_limit_keeps_direction_and_yaw_is_clamped() {
        // Two hands (one would steer as a leash, `one_hand_correction`).
        let mut g = irl1();
        let out = g.step(&[arm(20.0, 5.0, 0.0), arm(20.0, 5.0, 0.0)], 0.01);
        let t = out.twist;
        assert!(close(t.linear_speed_mps(), 0.45));
        assert!(close(t.y_mps / t.x_mps, 0.25));
        assert!(out.limited.linear_speed);
        let out = g.step(&[arm(40.0, 0.0, 30.0), ArmGuidanceInput::INVALID], 0.01);
        assert!(close(out.twist.yaw_radps, 0.5));
    }

    #[test]
    fn a_command_with_no_translation_is_a_rotation_in_place_exempt_from_the_radius() {
        let l = TwistLimits {
            max_linear_mps: 0.45,
            max_angular_radps: 0.5,
            icr_zone_ratio: Some(0.9),
            min_turning_radius_m: Some(0.35),
        };
        // Pure yaw: kept (clamped to the yaw limit only).
        let (t, f) = l.apply_command(Twist2::new(0.0, 0.0, 0.3));
        assert_eq!(t, Twist2::new(0.0, 0.0, 0.3));
        assert!(!f.any());
        let (t, f) = l.apply_command(Twist2::new(0.0, 0.0, -2.0));
        assert_eq!(t, Twist2::new(0.0, 0.0, -0.5));
        assert!(f.angular_speed && !f.turning_radius);
        // A residual translation below 1 mm/s is zeroed, not driven.
        let (t, _) = l.apply_command(Twist2::new(4e-4, -3e-4, 0.2));
        assert_eq!(t, Twist2::new(0.0, 0.0, 0.2));
        // Translating: the radius governs the turn, continuously from 1 mm/s up.
        let (t, f) = l.apply_command(Twist2::new(0.1, 0.0, 0.5));
        assert!(close(t.yaw_radps, 0.1 / 0.35) && f.turning_radius);
        let (t, _) = l.apply_command(Twist2::new(2e-3, 0.0, 0.5));
        assert!(close(t.yaw_radps, 2e-3 / 0.35));
        // Nothing to rotate, and non-finite input, are not rotations in place.
        assert!(!Twist2::ZERO.is_rotation_in_place());
        assert!(!Twist2::new(f64::NAN, 0.0, 0.3).is_rotation_in_place());
        assert_eq!(
            l.apply_command(Twist2::new(f64::NAN, 0.0, 0.3)).0,
            Twist2::ZERO
        );
    }

    #[test]
    fn icr_zone_sideways_pull_gives_nothing_diagonal_stays_in_zone() {
        let mut g = irl1();
        let out = g.step(&[arm(0.0, 8.0, 0.0), ArmGuidanceInput::INVALID], 0.01);
        assert_eq!(out.twist, Twist2::ZERO);
        assert!(out.limited.icr_zone);
        // Two hands (one would steer as a leash, `one_hand_correction`).
        let out = g.step(&[arm(2.5, 2.5, 0.0), arm(2.5, 2.5, 0.0)], 0.01);
        assert!(close(out.twist.x_mps, 0.15));
        assert!(close(out.twist.y_mps, 0.9 * 0.15));
        assert!(out.twist.y_mps.abs() < out.twist.x_mps.abs());
        // Backwards diagonal: the mirror zone.
        let out = g.step(&[arm(-5.0, 2.0, 0.0), ArmGuidanceInput::INVALID], 0.01);
        assert!(close(out.twist.x_mps, -0.15) && close(out.twist.y_mps, 0.06));
        assert!(!out.limited.icr_zone);
    }

    #[test]
    fn minimum_turning_radius() {
        let mut g = irl1();
        // 0.06 m/s forward with a strong torque: |yaw| <= 0.06 / 0.35.
        let out = g.step(&[arm(2.0, 0.0, 5.0), ArmGuidanceInput::INVALID], 0.01);
        assert!(close(out.twist.yaw_radps, 0.06 / 0.35), "{out:?}");
        assert!(out.limited.turning_radius);
        // Standing still, torque alone does not spin the robot.
        let out = g.step(&[arm(0.0, 0.0, 5.0), ArmGuidanceInput::INVALID], 0.01);
        assert_eq!(out.twist, Twist2::ZERO);
        // Disabled: torque alone rotates.
        let mut l = g.config().limits;
        l.min_turning_radius_m = None;
        g.set_limits(l).unwrap();
        let out = g.step(&[arm(0.0, 0.0, 5.0), ArmGuidanceInput::INVALID], 0.01);
        assert!(close(out.twist.yaw_radps, 0.4));
    }

    #[test]
    fn raised_arm_spins_on_the_spot_clockwise_for_a_clockwise_pull() {
        let mut g = irl1();
        let gain = RobotDescription::irl1().guidance.spin_gain_radps_per_n;
        // 10 N pushed clockwise around the pan axis at a 6 cm lever: −0.6 N·m.
        let raised = ArmGuidanceInput::new(PlanarWrench::new(6.0, 3.0, -2.0), 1.3, -0.6, 0.06);
        let out = g.step(&[raised, arm(10.0, 0.0, 0.0)], 0.01);
        assert!(out.spin);
        assert_eq!(out.arms, [ArmStatus::Spinning, ArmStatus::Overridden]);
        assert_eq!((out.twist.x_mps, out.twist.y_mps), (0.0, 0.0));
        assert!(close(out.twist.yaw_radps, -10.0 * gain), "{out:?}");
        // The same push at a 30 cm lever (five times the torque): the same rate.
        let raised = ArmGuidanceInput::new(PlanarWrench::ZERO, 1.3, -3.0, 0.3);
        let out = g.step(&[raised, ArmGuidanceInput::INVALID], 0.01);
        assert!(close(out.twist.yaw_radps, -10.0 * gain), "{out:?}");
        // Anticlockwise on the raised right arm; a hand over the axis counts as MIN_SPIN_LEVER_M.
        let raised = ArmGuidanceInput::new(PlanarWrench::ZERO, 1.3, 0.2, 0.01);
        let out = g.step(&[ArmGuidanceInput::INVALID, raised], 0.01);
        assert!(
            close(out.twist.yaw_radps, 0.2 / MIN_SPIN_LEVER_M * gain),
            "{out:?}"
        );
        // Disabled: the raised arm's wrench guides as usual.
        g.set_spin_tilt_threshold(None).unwrap();
        let raised = ArmGuidanceInput::new(PlanarWrench::new(6.0, 0.0, 0.0), 1.3, -3.0, 0.3);
        let out = g.step(&[raised, ArmGuidanceInput::INVALID], 0.01);
        assert!(!out.spin && close(out.twist.x_mps, 0.18));
    }

    #[test]
    fn bad_arms_contribute_nothing_and_are_flagged() {
        let mut g = irl1();
        let nan = arm(f64::NAN, 0.0, 0.0);
        let inf = ArmGuidanceInput::new(PlanarWrench::new(1.0, 0.0, 0.0), f64::INFINITY, 0.0, 0.3);
        let huge = arm(1e300, 1e300, 0.0);
        let mut not_valid = arm(10.0, 0.0, 0.0);
        not_valid.valid = false;
        for (bad, why) in [
            (nan, RejectReason::NonFinite),
            (inf, RejectReason::NonFinite),
            (huge, RejectReason::Implausible),
            (not_valid, RejectReason::NotValid),
        ] {
            let out = g.step(&[bad, arm(5.0, 0.0, 0.0)], 0.01);
            assert_eq!(out.arms[0], ArmStatus::Rejected(why));
            assert!(close(out.twist.x_mps, 0.15), "{why:?}: {out:?}");
        }
    }

    #[test]
    fn config_is_validated_and_kept_on_error() {
        let mut g = irl1();
        let before = *g.config();
        assert!(g.set_gains(-0.1, 0.08).is_err());
        assert!(g.set_gains(f64::NAN, 0.08).is_err());
        let mut l = before.limits;
        l.icr_zone_ratio = Some(1.0);
        assert!(g.set_limits(l).is_err());
        l.icr_zone_ratio = Some(0.5);
        l.max_linear_mps = 0.0;
        assert!(g.set_limits(l).is_err());
        assert!(AdmittanceParams::matching_linear(10.0, 2.0, 0.0, 0.08).is_err());
        assert_eq!(*g.config(), before);
        g.set_gains(0.05, 0.1).unwrap();
        let out = g.step(&[arm(2.0, 0.0, 0.0), ArmGuidanceInput::INVALID], 0.01);
        assert!(close(out.twist.x_mps, 0.1));
    }

    #[test]
    fn admittance_is_exact_and_settles_on_the_linear_law() {
        let mut lin = irl1();
        let mut adm = irl1();
        let p = AdmittanceParams::matching_linear(20.0, 4.0, 0.03, 0.08).unwrap();
        adm.set_mapping(VelocityMapping::Admittance(p)).unwrap();
        let mut l = adm.config().limits;
        l.min_turning_radius_m = None;
        adm.set_limits(l).unwrap();
        lin.set_limits(l).unwrap();
        let input = [arm(6.0, 2.0, 0.5), arm(2.0, 1.0, 1.0)];
        // Closed form after t: v = F/D (1 - exp(-D t / M)), here after 0.3 s in 30 steps.
        let mut out = adm.step(&input, 0.01);
        for _ in 1..30 {
            out = adm.step(&input, 0.01);
        }
        let tx = 8.0 * 0.03 * (1.0 - (-0.3_f64 / (20.0 * 0.03)).exp());
        let tw = 1.5 * 0.08 * (1.0 - (-0.3_f64 / (4.0 * 0.08)).exp());
        assert!(
            (out.twist.x_mps - tx).abs() < 1e-12,
            "{} vs {tx}",
            out.twist.x_mps
        );
        assert!((out.twist.yaw_radps - tw).abs() < 1e-12);
        // Steady state equals the linear law with D = 1 / k_f.
        for _ in 0..3000 {
            out = adm.step(&input, 0.01);
        }
        let want = lin.step(&input, 0.01).twist;
        assert!((out.twist.x_mps - want.x_mps).abs() < 1e-9);
        assert!((out.twist.y_mps - want.y_mps).abs() < 1e-9);
        assert!((out.twist.yaw_radps - want.yaw_radps).abs() < 1e-9);
        // A bad dt holds the state.
        let held = adm.step(&input, f64::NAN);
        assert!(held.dt_rejected && held.twist == out.twist);
    }

    fn any_f64() -> impl Strategy<Value = f64> {
        prop_oneof![
            4 => -100.0..100.0f64,
            1 => prop::num::f64::ANY,
            1 => prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)],
        ]
    }

    fn any_arm() -> impl Strategy<Value = ArmGuidanceInput> {
        (
            any_f64(),
            any_f64(),
            any_f64(),
            any_f64(),
            any_f64(),
            (any_f64(), any_f64(), any::<bool>()),
        )
            .prop_map(|(fx, fy, tau, tilt, pan, (lever, hand_y, valid))| {
                ArmGuidanceInput {
                    wrench: PlanarWrench::new(fx, fy, tau),
                    shoulder_tilt_rad: tilt,
                    pan_torque_nm: pan,
                    pan_lever_m: lever,
                    hand_y_m: hand_y,
                    valid,
                }
            })
    }

    proptest! {
        #[test]
        fn output_is_always_finite_and_within_limits(
            steps in prop::collection::vec((any_arm(), any_arm(), any_f64()), 1..20),
            admittance in any::<bool>(),
        ) {
            let mut g = irl1();
            if admittance {
                let p = AdmittanceParams::matching_linear(15.0, 3.0, 0.03, 0.08).unwrap();
                g.set_mapping(VelocityMapping::Admittance(p)).unwrap();
            }
            for (l, r, dt) in steps {
                let out = g.step(&[l, r], dt);
                let t = out.twist;
                prop_assert!(t.is_finite());
                prop_assert!(t.linear_speed_mps() <= 0.45 + 1e-12);
                prop_assert!(t.yaw_radps.abs() <= 0.50);
                prop_assert!(t.y_mps.abs() <= 0.9 * t.x_mps.abs());
                if !out.spin {
                    prop_assert!(t.yaw_radps.abs() <= t.linear_speed_mps() / 0.35 + 1e-12);
                } else {
                    prop_assert!(t.x_mps == 0.0 && t.y_mps == 0.0);
                }
            }
        }
    }
}

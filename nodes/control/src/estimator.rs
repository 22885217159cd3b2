//! Force estimation from the deflections of a compliant arm's joint springs (paper section
//! II, with the corrections of docs/DESIGN.md §4 and those for IRL-1's compliant shoulder roll).
//! `docs/ESTIMATOR.md` has the derivations, the measured errors of every mode and the
//! validity rules.
//!
//! # Model
//!
//! Each stiff joint `i` is an impedance-controlled torsion spring (see [`crate::impedance`]),
//! so in static equilibrium under a force `f_H` at the hand `{H}` (no hand torque: the paper
//! estimates three unknowns, not six) its deflection measures the external torque
//!
//! ```text
//! τ_i = k_i (q_i − q_ref,i) = (J_v,i)ᵀ f_H = (r_iH × f_H) · Z_i,
//! ```
//!
//! with `r_iH` from joint `i`'s axis to `{H}` and `Z_i` its axis, all in `{B}` and all at the
//! **measured** (deflected) pose. Paper numbering: joint 1 = shoulder pan (stiff), joint 2 =
//! shoulder tilt (free, `k2 = 0`), joint 3 = elbow (stiff). On IRL-1 the elbow is the fourth
//! joint (its `k4`, `θ4` play the role of `k3`, `θ3`) and the shoulder roll between them is a
//! spring too (Table II: 5 N·m/rad, not stiff enough to keep the elbow axis parallel to the
//! tilt axis: a 10 N side pull at home rolls the upper arm by 0.33 rad). Joints are picked by
//! their [`JointRole`].
//!
//! 1. **Zero moment about the free joint.** The tilt joint cannot hold a moment, so
//!    `(r_2H × f_H) · Z2 = 0` (eq. 1 as printed, `r_2H × f_H = 0`, is too strong): `f_H` lies
//!    in the *admissible plane* spanned by `û_A = r̂_2H` and `Z2`. Write
//!    `f_H = a û_A + s û_S` (eq. 5) with `û_S = unit(Z2 − (Z2 · û_A) û_A)`, the *side
//!    direction* ([`ArmGeometry::side_direction`]). The paper takes `f_S ∥ Z3 ∥ Z2`; on a
//!    4-DOF arm the elbow axis `Z3` leaves the plane as soon as the roll deflects, so every
//!    mode here uses `û_S` (the constraint is the tilt's, not the elbow's).
//! 2. **Moment arms** ([`ArmGeometry`]): `e_A = (r_3H × û_A) · Z3` (elbow, axial),
//!    `e_S = (r_3H × û_S) · Z3` (elbow, side: 0 on the 3-DOF arm and on IRL-1 with the roll at
//!    rest), `p_A = (r_1H × û_A) · Z1` and `p_S = (r_1H × û_S) · Z1` (pan). The roll joint's
//!    axis runs through the tilt joint, so an axial force has no roll moment:
//!    `(r_rH × û_A) · Z_r = 0`, `ρ_S = (r_rH × û_S) · Z_r`.
//! 3. **The stiff joints' equations** in `(a, s)`:
//!    `τ_pan = p_A a + p_S s`, `τ_elbow = e_A a + e_S s`, `τ_roll = ρ_S s`.
//! 4. **Base wrench** (eq. 8): `f_B = f_H`, `τ_B = r_BH × f_H`; a planar base uses only
//!    `f_Bx`, `f_By`, `τ_Bz` ([`BaseWrench`]).
//!
//! # Modes
//!
//! - [`EstimatorMode::Paper`] (`EstimatorMode::default()`, an `Estimator`'s initial mode; the guide
//!   node starts in `ExactLeastSquares`): the paper's virtual spring (eqs. 3-4) for `a`, eq. 6
//!   (signed and divided by its moment arm, docs/DESIGN.md §4.3) for `s`. On the 4-DOF arm the roll
//!   joint enters through the geometry (the measured pose) and one correction: with the roll
//!   deflected the side force bends the elbow too (`e_S ≠ 0`), which the printed method reads
//!   as a stretch of the arm (a 10 N side pull came out as (−4.2, 7.0) N); the virtual spring
//!   counts only the stretch of the axial part, `a = k_A (Δl_A − e_A e_S s / k_elbow)`, solved
//!   together with eq. 6 ([`paper_axial_force_n`]). An approximation: `k_A` is not the arm's
//!   radial stiffness (see below), so `|f_A|` is read at a fraction of its size and saturates.
//! - [`EstimatorMode::ExactAxial`]: the pan and elbow equations (the paper's two springs)
//!   solved exactly in closed form ([`exact_axial_force_n`], then [`side_force_n`]). Exact at
//!   equilibrium, with the roll deflected too. On the 3-DOF arm it is the printed eq. 2 solved
//!   for `|f_A|` (`e_S = 0`), then eq. 7 corrected.
//! - [`EstimatorMode::ExactLeastSquares`]: all three stiff joints (pan, roll, elbow) in
//!   (damped) least squares for `(a, s)`. Exact at equilibrium; the roll adds a third equation
//!   (redundancy, better conditioning where the pan moment arm vanishes, and a residual that
//!   shows when the readings fit no admissible hand force). The singular values of the system
//!   (metres, effective moment arms) are reported; below
//!   [`EstimatorThresholds::damping_onset_m`] a damping `λ² = onset² − σ_min²` fades the
//!   estimate smoothly (never overstating it), and below
//!   [`EstimatorThresholds::min_moment_arm_m`] the estimate is flagged invalid.
//!
//! # Validity
//!
//! A spring's deflection measures a torque only while its joint is off its stops: a stop
//! carries an unknown torque. The free tilt within [`EstimatorThresholds::tilt_limit_margin_rad`]
//! of a limit flags the estimate [`InvalidReason::JointAtLimit`] in every mode (issue 11: an
//! arm resting on its tilt stop read 277 N for 26 N applied; in the tests, one pushed down
//! onto it by 26 N read 71 N before this rule). A stiff joint within
//! [`EstimatorThresholds::joint_limit_margin_rad`] of a limit flags it in paper mode; the
//! exact modes leave that joint's equation out and solve the others, which with the tilt's
//! constraint still determine the force (least squares needs two of its three springs off
//! their stops, the closed form its pan and elbow), and they accept the result only if the
//! stop it implies pushes the way a stop can (into the joint's range, within the torque of
//! the margin): a joint that the estimated force would pull off its stop is not resting on
//! it under that force, so the estimate is refused. With too few springs left off their
//! stops (two stiff joints on stops, or one whose reduced system is too ill-conditioned)
//! least squares gives the springs' saturated reading instead (every equation, the stops'
//! shares taken as zero: [`Conditioning::saturated_stops`]), a force the pull's way and
//! smaller than it, provided it presses each of those joints into its stop. Then come the singular poses (a straight
//! elbow, an arm pointing straight up or down). An invalid estimate carries zero forces,
//! never NaN.
//!
//! # Scale of the paper's virtual spring
//!
//! A true axial force `a r̂_2H` loads the elbow with `τ3 = a m`, where
//! `m = e_A = ∂l_A/∂θ3 = −L2 L3 sin θ3 / l_A` (virtual work: the elbow moves the hand
//! radially at that rate). The spring deflects by `Δθ3 = a m / k3`, which changes the arm
//! length by `Δl_A ≈ m Δθ3 = a m² / k3`, so for small forces the paper's estimate is
//!
//! ```text
//! |f_A,paper| / |f_A,true| = k_A m² / k3 = k_A (L2 L3 sin θ3 / l_A)² / k3,
//! ```
//!
//! about 0.355 for IRL-1 at home (`k_A = 150 N/m`, `k3 = 5 N·m/rad`, `L2 = L3 = 0.25 m`,
//! `θ3 = 0.9 rad`, `l_A = 0.450 m`, `m = 0.109 m`); it falls as a pull straightens the elbow
//! (`|f̂| / |f|` = 0.27 at 10 N, 0.21 at 20 N, 0.11 at 60 N along the arm at home) and
//! exceeds 1 past an elbow angle of about 1.65 rad (pushes on a bent arm read up to 1.26 times
//! their size). `Δl_A` cannot exceed `L2 + L3 − l_A,ref = 0.05 m`, so with the roll at rest a
//! pull never reads more than `k_A · 0.05 = 7.5 N`. The paper's gains `k_f`, `k_τ` were tuned
//! by hand on top of this scale.

use crate::guidance::{ArmGuidanceInput, PlanarWrench};
use crate::kinematics::{ArmModel, ArmPoses, KinematicsError, MAX_DOF};
use handguide_protocol::robot::{ArmDescription, GuidanceParams, JointRole};
use nalgebra::{Matrix2, Unit, Vector2, Vector3};

/// Which estimate of the hand force to compute.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum EstimatorMode {
    /// The paper's virtual spring for `f_A` (eqs. 3-4, the side force's elbow deflection
    /// removed when the roll is deflected), then eq. 6 (signed) for `f_S`. An approximation.
    #[default]
    Paper,
    /// The pan and elbow springs solved exactly in closed form (eq. 2 and eq. 6 together).
    ExactAxial,
    /// The general exact static solution: least squares over every stiff joint with the free
    /// joint's zero-moment constraint built in.
    ExactLeastSquares,
}

/// Guards against dividing by vanishing moment arms, and against reading a joint that rests
/// on a stop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorThresholds {
    /// Smallest usable moment arm or singular value; below it the estimate is invalid.
    pub min_moment_arm_m: f64,
    /// Least-squares damping starts when the smallest singular value falls below this.
    pub damping_onset_m: f64,
    /// The free tilt joint counts as resting on a stop this close to one of its limits.
    pub tilt_limit_margin_rad: f64,
    /// A stiff joint counts as resting on a stop this close to one of its limits.
    pub joint_limit_margin_rad: f64,
}

impl Default for EstimatorThresholds {
    /// 1 cm and 2 cm: on IRL-1 the pan moment arm at home is 0.45 m and the elbow's 0.11 m.
    /// 0.02 rad (about 1°) for the tilt: the free joint drifts onto its stop under any moment,
    /// and a bumper or a soft limit starts to carry load just before it. 0.01 rad for the
    /// springs: encoder and calibration tolerance.
    fn default() -> Self {
        Self {
            min_moment_arm_m: 0.01,
            damping_onset_m: 0.02,
            tilt_limit_margin_rad: 0.02,
            joint_limit_margin_rad: 0.01,
        }
    }
}

/// Why an estimate carries no force.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum InvalidReason {
    /// A joint rests on (or is within its margin of) a stop: the stop carries an unknown
    /// torque, so the springs no longer measure the hand force. For the free tilt the force
    /// is then no longer confined to the admissible plane either.
    #[error(
        "joint {joint} ({role:?}) at {position_rad} rad is at its limit {limit_rad} rad: a stop carries part of the load"
    )]
    JointAtLimit {
        /// Index of the joint (0 = shoulder pan).
        joint: usize,
        /// Its role.
        role: JointRole,
        /// The measured position.
        position_rad: f64,
        /// The limit it is at.
        limit_rad: f64,
    },
    /// `(r_1H × û_S) · Z1` is too small: the arm lies (nearly) in a vertical plane through
    /// the pan axis (pointing straight up or down, or lifted by its gripper in that plane), so
    /// the pan spring cannot tell the side force.
    #[error("pan moment arm {moment_arm_m} m is too small (arm near vertical)")]
    PanMomentArmTooSmall {
        /// The signed moment arm.
        moment_arm_m: f64,
    },
    /// `(r_3H × r̂_2H) · Z3` is too small: the arm is (nearly) straight, so the elbow spring
    /// cannot tell the axial force.
    #[error("elbow moment arm {moment_arm_m} m is too small (arm near straight)")]
    ElbowMomentArmTooSmall {
        /// The signed moment arm.
        moment_arm_m: f64,
    },
    /// The system of the stiff joints' equations is (nearly) rank deficient.
    #[error("the joint equations are ill conditioned (smallest singular value {sigma_min_m} m)")]
    IllConditioned {
        /// Its smallest singular value.
        sigma_min_m: f64,
    },
    /// `r_2H` vanishes or is parallel to the tilt axis: no admissible plane.
    #[error("degenerate arm geometry: r_2H is zero or along the tilt axis")]
    DegenerateGeometry,
}

impl InvalidReason {
    /// A short snake-case name of the reason (for counters and logs), without its values.
    pub fn word(&self) -> &'static str {
        match self {
            InvalidReason::JointAtLimit { .. } => "joint_at_limit",
            InvalidReason::PanMomentArmTooSmall { .. } => "pan_moment_arm_too_small",
            InvalidReason::ElbowMomentArmTooSmall { .. } => "elbow_moment_arm_too_small",
            InvalidReason::IllConditioned { .. } => "ill_conditioned",
            InvalidReason::DegenerateGeometry => "degenerate_geometry",
        }
    }
}

/// Whether an estimate's forces can be used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Validity {
    /// The forces are an estimate.
    Valid,
    /// The forces are zero because of this.
    Invalid(InvalidReason),
}

/// Conditioning of the least-squares solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeastSquaresReport {
    /// Smallest singular value of the stiff-joint system (an effective moment arm).
    pub sigma_min_m: f64,
    /// Largest singular value.
    pub sigma_max_m: f64,
    /// Damping `λ` applied (0 when well conditioned).
    pub damping_m: f64,
    /// Root-sum-square torque residual `|M x − τ|` (0 for a consistent, undamped solve: a
    /// large one means the readings fit no admissible hand force, e.g. a joint on a stop).
    pub residual_nm: f64,
}

/// The moment arms the closed forms divide by, and the least-squares report if that mode ran.
/// Computed at every pose, also when the estimate is invalid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conditioning {
    /// `p_S = (r_1H × û_S) · Z1`: the pan moment arm of the side force (eq. 7's denominator).
    pub pan_moment_arm_m: f64,
    /// `e_A = (r_3H × r̂_2H) · Z3`: the elbow moment arm of the axial force (eq. 2).
    pub elbow_moment_arm_m: f64,
    /// `e_S = (r_3H × û_S) · Z3`: the elbow moment arm of the side force (0 with the roll at
    /// rest; what couples a side pull into the paper's virtual spring).
    pub elbow_side_moment_arm_m: f64,
    /// Present in [`EstimatorMode::ExactLeastSquares`]: the report of the last system it
    /// solved (the full one for a saturated reading, else the one without the stops' rows).
    pub least_squares: Option<LeastSquaresReport>,
    /// The stiff joints resting on a stop whose equation an exact mode left out (joint
    /// indices; paper mode refuses such a pose instead and lists none).
    pub read_past_stops: JointSet,
    /// The stiff joints on a stop that least squares could not read past (fewer than two
    /// springs left off their stops, or too ill-conditioned without them): the estimate is
    /// then the springs' saturated reading, their equations kept as if the stops carried
    /// nothing ([`Estimator::estimate`]). Empty otherwise.
    pub saturated_stops: JointSet,
}

/// A set of joint indices below [`MAX_DOF`] (a bit each).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct JointSet(u8);

impl JointSet {
    /// No joint.
    pub const EMPTY: JointSet = JointSet(0);

    /// Whether `joint` is in the set.
    pub fn contains(self, joint: usize) -> bool {
        joint < MAX_DOF && self.0 & (1 << joint) != 0
    }

    /// The set with `joint` added (indices at or past [`MAX_DOF`] are ignored).
    pub fn with(self, joint: usize) -> JointSet {
        if joint < MAX_DOF {
            JointSet(self.0 | (1 << joint))
        } else {
            self
        }
    }

    /// Whether the set is empty.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The indices in increasing order.
    pub fn iter(self) -> impl Iterator<Item = usize> {
        (0..MAX_DOF).filter(move |&j| self.contains(j))
    }
}

/// The wrench of the hand force about the origin of `{B}` (eq. 8).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaseWrench {
    /// `f_B = f_H`.
    pub force_n: Vector3<f64>,
    /// `τ_B = r_BH × f_H`.
    pub torque_nm: Vector3<f64>,
}

impl BaseWrench {
    /// Eq. 8 for a force `hand_force_n` applied at `base_to_hand_m` (`r_BH`).
    ///
    /// ```
    /// use handguide_control::estimator::BaseWrench;
    /// use nalgebra::Vector3;
    ///
    /// // Pulling a left (+y) hand straight forward yaws the base clockwise: τ_z = −y F.
    /// let w = BaseWrench::from_hand_force(&Vector3::new(0.5, 0.27, 1.05), &Vector3::new(10.0, 0.0, 0.0));
    /// assert!((w.planar().tau_z_nm + 2.7).abs() < 1e-12);
    /// ```
    pub fn from_hand_force(base_to_hand_m: &Vector3<f64>, hand_force_n: &Vector3<f64>) -> Self {
        Self {
            force_n: *hand_force_n,
            torque_nm: base_to_hand_m.cross(hand_force_n),
        }
    }

    /// The part that moves a planar base: `f_Bx`, `f_By`, `τ_Bz`.
    pub fn planar(&self) -> PlanarWrench {
        PlanarWrench::new(self.force_n.x, self.force_n.y, self.torque_nm.z)
    }
}

/// The paper's vectors at one pose, all in `{B}`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmGeometry {
    /// `r_BH`: from the origin of `{B}` to the hand.
    pub r_bh_m: Vector3<f64>,
    /// `r_1H`: from the pan joint's origin to the hand.
    pub r_1h_m: Vector3<f64>,
    /// `r_2H`: from the tilt joint's origin to the hand.
    pub r_2h_m: Vector3<f64>,
    /// `r_3H`: from the elbow joint's origin to the hand.
    pub r_3h_m: Vector3<f64>,
    /// `Z1`: pan axis.
    pub z1: Unit<Vector3<f64>>,
    /// `Z2`: tilt axis.
    pub z2: Unit<Vector3<f64>>,
    /// `Z3`: elbow axis (paper joint 3).
    pub z3: Unit<Vector3<f64>>,
}

impl ArmGeometry {
    /// Extracts the vectors from `poses` given the joint indices of pan, tilt and elbow.
    ///
    /// # Panics
    /// If an index is `>= poses.dof()`.
    pub fn new(poses: &ArmPoses, pan: usize, tilt: usize, elbow: usize) -> Self {
        let hand = poses.hand_position_m();
        Self {
            r_bh_m: hand,
            r_1h_m: hand - poses.joint_origin_m(pan),
            r_2h_m: hand - poses.joint_origin_m(tilt),
            r_3h_m: hand - poses.joint_origin_m(elbow),
            z1: poses.joint_axis(pan),
            z2: poses.joint_axis(tilt),
            z3: poses.joint_axis(elbow),
        }
    }

    /// The hand's distance from the pan axis, `|r_1H − (r_1H · Z1) Z1|`.
    pub fn pan_lever_m(&self) -> f64 {
        let along = self.r_1h_m.dot(&self.z1);
        (self.r_1h_m - self.z1.into_inner() * along).norm()
    }

    /// `l_A = |r_2H|` (eq. 3).
    pub fn arm_length_m(&self) -> f64 {
        self.r_2h_m.norm()
    }

    /// `û_A = r̂_2H`, if `r_2H` is not (nearly) zero.
    pub fn arm_direction(&self) -> Option<Unit<Vector3<f64>>> {
        Unit::try_new(self.r_2h_m, 1e-9)
    }

    /// `û_S = unit(Z2 − (Z2 · û_A) û_A)`: the side direction of the admissible plane, the unit
    /// vector of that plane across the arm. Equal to `Z2` (and to the paper's `Z3`) when the
    /// hand lies in the plane of the tilt joint, as on the 3-DOF arm and on IRL-1 with the
    /// roll at rest; `None` if `r_2H` vanishes or runs along `Z2`.
    ///
    /// ```
    /// use handguide_control::estimator::ArmGeometry;
    /// use nalgebra::Vector3;
    ///
    /// // Hand ahead and 5 cm off the tilt joint's plane (a rolled upper arm): û_S ⟂ r_2H.
    /// let g = ArmGeometry {
    ///     r_bh_m: Vector3::zeros(),
    ///     r_1h_m: Vector3::new(0.45, 0.05, 0.0),
    ///     r_2h_m: Vector3::new(0.45, -0.05, 0.0),
    ///     r_3h_m: Vector3::new(0.2, -0.05, 0.1),
    ///     z1: Vector3::z_axis(),
    ///     z2: -Vector3::y_axis(),
    ///     z3: -Vector3::y_axis(),
    /// };
    /// let u = g.side_direction().unwrap();
    /// assert!(u.dot(&g.r_2h_m).abs() < 1e-12 && u.y < -0.99);
    /// ```
    pub fn side_direction(&self) -> Option<Unit<Vector3<f64>>> {
        let u = self.arm_direction()?.into_inner();
        let z2 = self.z2.into_inner();
        Unit::try_new(z2 - u * z2.dot(&u), 1e-9)
    }

    /// `(û_A, û_S)`, the orthonormal basis of the admissible plane.
    pub fn admissible_basis(&self) -> Option<(Vector3<f64>, Vector3<f64>)> {
        Some((
            self.arm_direction()?.into_inner(),
            self.side_direction()?.into_inner(),
        ))
    }

    /// `p_S = (r_1H × û_S) · Z1`, the pan moment arm of a unit side force (eq. 7's divisor;
    /// 0 without a side direction).
    pub fn pan_moment_arm_m(&self) -> f64 {
        self.side_direction()
            .map_or(0.0, |u| self.r_1h_m.cross(&u).dot(&self.z1))
    }

    /// `p_A = (r_1H × û_A) · Z1`, the pan moment arm of a unit axial force (nonzero because
    /// the tilt joint sits off the pan axis).
    pub fn pan_axial_moment_arm_m(&self) -> f64 {
        self.arm_direction()
            .map_or(0.0, |u| self.r_1h_m.cross(&u).dot(&self.z1))
    }

    /// `e_A = (r_3H × û_A) · Z3`, the elbow moment arm of a unit axial force (0 if `r_2H` = 0).
    pub fn elbow_moment_arm_m(&self) -> f64 {
        self.arm_direction()
            .map_or(0.0, |u| self.r_3h_m.cross(&u).dot(&self.z3))
    }

    /// `e_S = (r_3H × û_S) · Z3`, the elbow moment arm of a unit side force: 0 while the
    /// elbow axis is parallel to the tilt axis, growing with the angle the roll turns it by.
    pub fn elbow_side_moment_arm_m(&self) -> f64 {
        self.side_direction()
            .map_or(0.0, |u| self.r_3h_m.cross(&u).dot(&self.z3))
    }

    /// Angle of `r_2H` above the horizontal plane of `{B}` (0 = hand level with the shoulder).
    pub fn hand_elevation_rad(&self) -> f64 {
        self.arm_direction()
            .map_or(0.0, |u| u.z.clamp(-1.0, 1.0).asin())
    }
}

/// The paper's virtual spring (eqs. 3-4): `f_A = k_A (l_A − l_A,ref) r̂_2H`.
///
/// Positive `Δl_A` (arm stretched) gives a force pointing out along the arm: a pull.
///
/// ```
/// use handguide_control::estimator::virtual_spring_force_n;
/// use nalgebra::Vector3;
///
/// let f = virtual_spring_force_n(150.0, 0.46, 0.45, &Vector3::new(0.46, 0.0, 0.0));
/// assert!((f - Vector3::new(1.5, 0.0, 0.0)).norm() < 1e-9);
/// ```
pub fn virtual_spring_force_n(
    k_a_n_per_m: f64,
    arm_length_m: f64,
    reference_arm_length_m: f64,
    r_2h_m: &Vector3<f64>,
) -> Vector3<f64> {
    match Unit::try_new(*r_2h_m, 1e-9) {
        Some(u) => u.into_inner() * (k_a_n_per_m * (arm_length_m - reference_arm_length_m)),
        None => Vector3::zeros(),
    }
}

/// Paper mode's axial force on an arm whose elbow axis may be rolled out of the tilt plane:
/// the virtual spring (eq. 4) counting only the stretch the axial part causes, solved with
/// eq. 6 for the side part,
///
/// ```text
/// a = k_A (Δl_A − e_A e_S s / k_elbow),   τ_pan = p_A a + p_S s
///   ⇒ a = (k_A Δl_A p_S − c τ_pan) / (p_S − c p_A),   c = k_A e_A e_S / k_elbow,
/// ```
///
/// `f_A = a r̂_2H`. With the roll at rest (or on a 3-DOF arm) `e_S = 0` and this is eq. 4 as
/// printed. The side force `s` bends the elbow by `e_S s / k_elbow` when the roll has turned
/// the elbow axis, which lengthens the arm by `e_A` times that (first order): the printed
/// method reads it as an axial force (a 10 N side pull at home read as (−4.2, 7.0) N).
///
/// Refused when the pan moment arm `p_S` or the denominator is below `min_moment_arm_m`.
///
/// ```
/// use handguide_control::estimator::{paper_axial_force_n, ArmGeometry};
/// use nalgebra::Vector3;
///
/// // Roll at rest: the virtual spring as printed, whatever the pan torque.
/// let g = ArmGeometry {
///     r_bh_m: Vector3::zeros(),
///     r_1h_m: Vector3::new(0.45, 0.05, 0.0),
///     r_2h_m: Vector3::new(0.45, 0.0, 0.0),
///     r_3h_m: Vector3::new(0.2, 0.0, 0.1),
///     z1: Vector3::z_axis(),
///     z2: -Vector3::y_axis(),
///     z3: -Vector3::y_axis(),
/// };
/// let f = paper_axial_force_n(150.0, 0.01, 5.0, 3.0, &g, 0.01).unwrap();
/// assert!((f - Vector3::new(1.5, 0.0, 0.0)).norm() < 1e-12);
/// ```
pub fn paper_axial_force_n(
    k_a_n_per_m: f64,
    arm_length_change_m: f64,
    elbow_stiffness_nm_per_rad: f64,
    pan_torque_nm: f64,
    geometry: &ArmGeometry,
    min_moment_arm_m: f64,
) -> Result<Vector3<f64>, InvalidReason> {
    let (u_a, _) = geometry
        .admissible_basis()
        .ok_or(InvalidReason::DegenerateGeometry)?;
    let p_s = geometry.pan_moment_arm_m();
    if p_s.abs() < min_moment_arm_m {
        return Err(InvalidReason::PanMomentArmTooSmall { moment_arm_m: p_s });
    }
    let c = k_a_n_per_m * geometry.elbow_moment_arm_m() * geometry.elbow_side_moment_arm_m()
        / elbow_stiffness_nm_per_rad;
    let denominator_m = p_s - c * geometry.pan_axial_moment_arm_m();
    if denominator_m.abs() < min_moment_arm_m {
        return Err(InvalidReason::IllConditioned {
            sigma_min_m: denominator_m.abs(),
        });
    }
    let a = (k_a_n_per_m * arm_length_change_m * p_s - c * pan_torque_nm) / denominator_m;
    Ok(u_a * a)
}

/// The exact axial force from the pan and elbow springs (eq. 2 and eq. 6 solved together):
///
/// ```text
/// τ_elbow = e_A a + e_S s,   τ_pan = p_A a + p_S s
///   ⇒ a = (τ_elbow p_S − e_S τ_pan) / (e_A p_S − e_S p_A),   f_A = a r̂_2H.
/// ```
///
/// On the 3-DOF arm (and on IRL-1 with the roll at rest) `e_S = 0` and this is the paper's
/// `|f_A| = τ3 / ((r_3H × r̂_2H) · Z3)`, sign kept. With the roll deflected the side force
/// loads the elbow too, and dividing the elbow torque by `e_A` alone (what this function did
/// before) was off by up to 2.9 times the force over the tests' grid of IRL-1 poses.
///
/// The torques are the external ones the springs balance, `k (θ − θ_ref)`. Refused when the
/// elbow moment arm `e_A` (arm nearly straight), the pan moment arm `p_S` (arm nearly
/// vertical) or the smallest singular value of the 2 × 2 system is below
/// `min_moment_arm_m`.
///
/// ```
/// use handguide_control::estimator::{exact_axial_force_n, ArmGeometry};
/// use nalgebra::Vector3;
///
/// // A planar arm bent 90° at the elbow: upper arm along x, forearm along z, axes along -y.
/// let g = ArmGeometry {
///     r_bh_m: Vector3::new(0.25, 0.0, 0.25),
///     r_1h_m: Vector3::new(0.25, 0.0, 0.25),
///     r_2h_m: Vector3::new(0.25, 0.0, 0.25),
///     r_3h_m: Vector3::new(0.0, 0.0, 0.25),
///     z1: Vector3::z_axis(),
///     z2: -Vector3::y_axis(),
///     z3: -Vector3::y_axis(),
/// };
/// // Moment arm: −L2 L3 sin 90° / l_A = −0.0625 / 0.3536.
/// let f = exact_axial_force_n(0.0, -0.1768, &g, 0.01).unwrap();
/// assert!((f.norm() - 1.0).abs() < 1e-3 && f.x > 0.0);
/// ```
pub fn exact_axial_force_n(
    pan_torque_nm: f64,
    elbow_torque_nm: f64,
    geometry: &ArmGeometry,
    min_moment_arm_m: f64,
) -> Result<Vector3<f64>, InvalidReason> {
    let (u_a, _) = geometry
        .admissible_basis()
        .ok_or(InvalidReason::DegenerateGeometry)?;
    let e_a = geometry.elbow_moment_arm_m();
    if e_a.abs() < min_moment_arm_m {
        return Err(InvalidReason::ElbowMomentArmTooSmall { moment_arm_m: e_a });
    }
    let p_s = geometry.pan_moment_arm_m();
    if p_s.abs() < min_moment_arm_m {
        return Err(InvalidReason::PanMomentArmTooSmall { moment_arm_m: p_s });
    }
    let e_s = geometry.elbow_side_moment_arm_m();
    let p_a = geometry.pan_axial_moment_arm_m();
    let m = Matrix2::new(e_a, e_s, p_a, p_s);
    let (sigma_min_m, _) = singular_values_2x2(&(m.transpose() * m));
    if sigma_min_m < min_moment_arm_m {
        return Err(InvalidReason::IllConditioned { sigma_min_m });
    }
    let a = (elbow_torque_nm * p_s - e_s * pan_torque_nm) / (e_a * p_s - e_s * p_a);
    Ok(u_a * a)
}

/// The side force from the pan joint's external torque (eqs. 6-7, signed and divided by the
/// moment arm): `f_S = s û_S`, `s = (τ1 − (r_1H × f_A) · Z1) / ((r_1H × û_S) · Z1)`.
///
/// `û_S` is the admissible side direction ([`ArmGeometry::side_direction`]), the paper's `Z3`
/// on a 3-DOF arm; the elbow axis itself leaves the admissible plane when a roll joint turns
/// it. `pan_torque_nm` is the external torque the pan spring balances, `k1 (θ1 − θ1,ref)`.
/// Refused when the moment arm is below `min_moment_arm_m` (arm nearly vertical).
///
/// ```
/// use handguide_control::estimator::{side_force_n, ArmGeometry};
/// use nalgebra::Vector3;
///
/// // Arm straight ahead (x), tilt axis -y: a force along -y pans the hand clockwise.
/// let g = ArmGeometry {
///     r_bh_m: Vector3::new(0.5, 0.0, 1.0),
///     r_1h_m: Vector3::new(0.5, 0.0, 0.0),
///     r_2h_m: Vector3::new(0.5, 0.0, 0.0),
///     r_3h_m: Vector3::new(0.25, 0.0, 0.0),
///     z1: Vector3::z_axis(),
///     z2: -Vector3::y_axis(),
///     z3: -Vector3::y_axis(),
/// };
/// let f = side_force_n(-1.0, &Vector3::zeros(), &g, 0.01).unwrap();
/// assert!((f - Vector3::new(0.0, -2.0, 0.0)).norm() < 1e-12);
/// ```
pub fn side_force_n(
    pan_torque_nm: f64,
    axial_force_n: &Vector3<f64>,
    geometry: &ArmGeometry,
    min_moment_arm_m: f64,
) -> Result<Vector3<f64>, InvalidReason> {
    let u_s = geometry
        .side_direction()
        .ok_or(InvalidReason::DegenerateGeometry)?;
    let moment_arm_m = geometry.pan_moment_arm_m();
    if moment_arm_m.abs() < min_moment_arm_m {
        return Err(InvalidReason::PanMomentArmTooSmall { moment_arm_m });
    }
    let axial_moment_nm = geometry.r_1h_m.cross(axial_force_n).dot(&geometry.z1);
    let s = (pan_torque_nm - axial_moment_nm) / moment_arm_m;
    Ok(u_s.into_inner() * s)
}

/// Everything the estimator says about one arm at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceEstimate {
    /// The mode that produced it.
    pub mode: EstimatorMode,
    /// Whether the forces are usable; when invalid they are all zero (never NaN).
    pub validity: Validity,
    /// `f_H` in `{B}`: the estimated force the person applies at the hand.
    pub hand_force_n: Vector3<f64>,
    /// `f_A`, the part along `r̂_2H` (positive along it: a pull outward).
    pub axial_force_n: Vector3<f64>,
    /// `f_S`, the part across the arm, along the admissible side direction `û_S` (see
    /// [`ArmGeometry::side_direction`]).
    pub side_force_n: Vector3<f64>,
    /// Eq. 8: the hand force as a wrench about the origin of `{B}`.
    pub base_wrench: BaseWrench,
    /// The planar part `f_Bx`, `f_By`, `τ_Bz` that guidance maps to a velocity.
    pub planar: PlanarWrench,
    /// `r_BH`, where the hand is in `{B}`.
    pub hand_position_m: Vector3<f64>,
    /// `l_A = |r_2H|`.
    pub arm_length_m: f64,
    /// `Δl_A = l_A − l_A,ref`.
    pub arm_length_change_m: f64,
    /// The tilt joint's coordinate (paper θ2; IRL-1: 0 = upper arm horizontal, > 0 raises it).
    pub shoulder_tilt_rad: f64,
    /// Angle of `r_2H` above the horizontal (0 = hand level with the shoulder).
    pub hand_elevation_rad: f64,
    /// `k1 (θ1 − θ1,ref)`: external torque about the pan axis `Z1` (+z up on IRL-1), positive
    /// counter-clockwise seen from above. Reported even when the forces are not valid (with
    /// the pan itself on a stop it is the spring's share only, an underestimate).
    pub pan_torque_nm: f64,
    /// The hand's distance from the pan axis: `|r_1H|` across `Z1`.
    pub pan_lever_m: f64,
    /// Moment arms and least-squares conditioning.
    pub conditioning: Conditioning,
}

impl ForceEstimate {
    /// Whether the forces are usable.
    pub fn is_valid(&self) -> bool {
        self.validity == Validity::Valid
    }

    /// The reason the forces are not usable, if any.
    pub fn invalid_reason(&self) -> Option<InvalidReason> {
        match self.validity {
            Validity::Valid => None,
            Validity::Invalid(r) => Some(r),
        }
    }

    /// What [`crate::guidance`] needs from this arm.
    ///
    /// A singular pose or a joint on a stop is not a fault: the joint readings are good, only
    /// the force is unobservable. So an estimate flagged [`Validity::Invalid`] still goes to
    /// guidance as a *valid* input with a zero wrench, which commands no translation, and with
    /// the tilt angle and pan torque, which on-the-spot rotation needs precisely when the arm
    /// is raised toward vertical (where paper mode's pan moment arm vanishes) or onto its
    /// tilt stop (the pan spring still measures the twist then). Faulted readings never
    /// get here: [`Estimator::estimate`] returns `Err` and the caller sends
    /// [`ArmGuidanceInput::INVALID`].
    pub fn guidance_input(&self) -> ArmGuidanceInput {
        ArmGuidanceInput {
            wrench: self.planar,
            shoulder_tilt_rad: self.shoulder_tilt_rad,
            pan_torque_nm: self.pan_torque_nm,
            pan_lever_m: self.pan_lever_m,
            hand_y_m: self.hand_position_m.y,
            valid: true,
        }
    }
}

/// Why the estimator could not be built, configured or run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimatorError {
    /// The joint values were refused (wrong length, non-finite value: the joint is named).
    #[error(transparent)]
    Kinematics(#[from] KinematicsError),
    /// The arm has no joint with this role.
    #[error("the arm has no {0:?} joint")]
    MissingRole(JointRole),
    /// A parameter is out of range.
    #[error("estimator parameter `{name}` = {value} is not allowed: {reason}")]
    InvalidParameter {
        /// Parameter name.
        name: &'static str,
        /// Refused value.
        value: f64,
        /// Why.
        reason: &'static str,
    },
}

fn invalid_parameter(name: &'static str, value: f64, reason: &'static str) -> EstimatorError {
    EstimatorError::InvalidParameter {
        name,
        value,
        reason,
    }
}

/// The force estimator of one arm. Build once; [`Estimator::estimate`] every cycle (no
/// allocation).
///
/// ```
/// use handguide_control::estimator::{Estimator, EstimatorMode, InvalidReason};
/// use handguide_protocol::robot::RobotDescription;
///
/// let robot = RobotDescription::irl1();
/// let mut est = Estimator::new(&robot.arms.left, robot.gravity_mps2, &robot.guidance).unwrap();
/// assert_eq!(est.mode(), EstimatorMode::Paper);
/// // At the rest pose nothing is deflected: no force.
/// let e = est.estimate(&[0.0, -0.45, 0.0, 0.9]).unwrap();
/// assert!(e.is_valid() && e.hand_force_n.norm() < 1e-12);
/// // Pan deflected clockwise (seen from above) by a pull across the hand.
/// est.set_mode(EstimatorMode::ExactLeastSquares);
/// let e = est.estimate(&[-0.1, -0.45, 0.0, 0.9]).unwrap();
/// assert!(e.pan_torque_nm < 0.0 && e.hand_force_n.y < 0.0);
/// // Raised onto the tilt stop (1.6 rad): the springs no longer measure the hand force.
/// let e = est.estimate(&[-0.1, 1.6, 0.0, 0.9]).unwrap();
/// assert!(matches!(e.invalid_reason(), Some(InvalidReason::JointAtLimit { joint: 1, .. })));
/// // A NaN reading is refused, naming the joint.
/// assert!(est.estimate(&[0.0, -0.45, f64::NAN, 0.9]).unwrap_err().to_string().contains("shoulder_roll"));
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Estimator {
    model: ArmModel,
    mode: EstimatorMode,
    k_a_n_per_m: f64,
    thresholds: EstimatorThresholds,
    stiffness_nm_per_rad: [f64; MAX_DOF],
    reference_rad: [f64; MAX_DOF],
    min_rad: [f64; MAX_DOF],
    max_rad: [f64; MAX_DOF],
    reference_arm_length_m: f64,
    pan: usize,
    tilt: usize,
    elbow: usize,
}

impl Estimator {
    /// An estimator for `arm`, with the description's stiffnesses, rest angles and joint
    /// limits and `params.k_a_n_per_m`, in [`EstimatorMode::Paper`].
    pub fn new(
        arm: &ArmDescription,
        gravity_mps2: f64,
        params: &GuidanceParams,
    ) -> Result<Self, EstimatorError> {
        Self::from_model(ArmModel::new(arm, gravity_mps2)?, params.k_a_n_per_m)
    }

    /// An estimator over an existing model (its joints' limits are the stops).
    pub fn from_model(model: ArmModel, k_a_n_per_m: f64) -> Result<Self, EstimatorError> {
        let role = |r| model.joint_index(r).ok_or(EstimatorError::MissingRole(r));
        let (pan, tilt, elbow) = (
            role(JointRole::Pan)?,
            role(JointRole::Tilt)?,
            role(JointRole::Elbow)?,
        );
        let mut stiffness_nm_per_rad = [0.0; MAX_DOF];
        let mut reference_rad = [0.0; MAX_DOF];
        let mut min_rad = [0.0; MAX_DOF];
        let mut max_rad = [0.0; MAX_DOF];
        for (i, j) in model.joints().iter().enumerate() {
            stiffness_nm_per_rad[i] = j.impedance.stiffness_nm_per_rad;
            reference_rad[i] = j.impedance.neutral_rad;
            if !(j.limits.min_rad.is_finite()
                && j.limits.max_rad.is_finite()
                && j.limits.min_rad < j.limits.max_rad)
            {
                return Err(invalid_parameter(
                    "limits.max_rad",
                    j.limits.max_rad,
                    "joint limits must be finite with min_rad < max_rad",
                ));
            }
            min_rad[i] = j.limits.min_rad;
            max_rad[i] = j.limits.max_rad;
        }
        let mut est = Self {
            model,
            mode: EstimatorMode::default(),
            k_a_n_per_m: 0.0,
            thresholds: EstimatorThresholds::default(),
            stiffness_nm_per_rad,
            reference_rad,
            min_rad,
            max_rad,
            reference_arm_length_m: 0.0,
            pan,
            tilt,
            elbow,
        };
        est.set_k_a(k_a_n_per_m)?;
        for i in 0..est.model.dof() {
            if i != tilt {
                est.set_stiffness(i, est.stiffness_nm_per_rad[i])?;
            }
        }
        let reference = est.reference_rad;
        est.set_reference_rad(&reference[..est.model.dof()])?;
        Ok(est)
    }

    /// The arm model.
    pub fn model(&self) -> &ArmModel {
        &self.model
    }

    /// The current mode.
    pub fn mode(&self) -> EstimatorMode {
        self.mode
    }

    /// Switches mode at run time.
    pub fn set_mode(&mut self, mode: EstimatorMode) {
        self.mode = mode;
    }

    /// The virtual spring constant `k_A`.
    pub fn k_a(&self) -> f64 {
        self.k_a_n_per_m
    }

    /// Sets `k_A` (finite, > 0).
    pub fn set_k_a(&mut self, k_a_n_per_m: f64) -> Result<(), EstimatorError> {
        if !(k_a_n_per_m.is_finite() && k_a_n_per_m > 0.0) {
            return Err(invalid_parameter(
                "k_a_n_per_m",
                k_a_n_per_m,
                "must be finite and > 0",
            ));
        }
        self.k_a_n_per_m = k_a_n_per_m;
        Ok(())
    }

    /// The singularity and joint-limit guards.
    pub fn thresholds(&self) -> EstimatorThresholds {
        self.thresholds
    }

    /// Sets the guards (finite, `0 < min_moment_arm_m <= damping_onset_m`, margins `>= 0`).
    pub fn set_thresholds(&mut self, t: EstimatorThresholds) -> Result<(), EstimatorError> {
        if !(t.min_moment_arm_m.is_finite() && t.min_moment_arm_m > 0.0) {
            return Err(invalid_parameter(
                "min_moment_arm_m",
                t.min_moment_arm_m,
                "must be finite and > 0",
            ));
        }
        if !(t.damping_onset_m.is_finite() && t.damping_onset_m >= t.min_moment_arm_m) {
            return Err(invalid_parameter(
                "damping_onset_m",
                t.damping_onset_m,
                "must be finite and >= min_moment_arm_m",
            ));
        }
        for (name, margin) in [
            ("tilt_limit_margin_rad", t.tilt_limit_margin_rad),
            ("joint_limit_margin_rad", t.joint_limit_margin_rad),
        ] {
            if !(margin.is_finite() && margin >= 0.0) {
                return Err(invalid_parameter(name, margin, "must be finite and >= 0"));
            }
        }
        self.thresholds = t;
        Ok(())
    }

    /// The stiffness the estimator assumes for each joint (mirror of the impedance gains).
    pub fn stiffness_nm_per_rad(&self) -> &[f64] {
        &self.stiffness_nm_per_rad[..self.model.dof()]
    }

    /// Sets the stiffness of a stiff joint (finite, > 0). The free tilt joint's stiffness is
    /// zero by definition and cannot be set.
    pub fn set_stiffness(&mut self, joint: usize, k_nm_per_rad: f64) -> Result<(), EstimatorError> {
        if joint >= self.model.dof() || joint == self.tilt {
            return Err(invalid_parameter(
                "joint",
                joint as f64,
                "must be a stiff joint of the arm",
            ));
        }
        if !(k_nm_per_rad.is_finite() && k_nm_per_rad > 0.0) {
            return Err(invalid_parameter(
                "stiffness_nm_per_rad",
                k_nm_per_rad,
                "must be finite and > 0",
            ));
        }
        self.stiffness_nm_per_rad[joint] = k_nm_per_rad;
        Ok(())
    }

    /// The spring references (rest angles) the deflections are measured from.
    pub fn reference_rad(&self) -> &[f64] {
        &self.reference_rad[..self.model.dof()]
    }

    /// Sets every joint's spring reference (mirror of the impedance controller's), and the
    /// reference arm length `l_A,ref = |r_2H|` at that pose. The tilt entry is ignored by
    /// the forces (the joint is free) but kept for the length computation.
    pub fn set_reference_rad(&mut self, reference_rad: &[f64]) -> Result<(), EstimatorError> {
        let poses = self.model.forward(reference_rad)?;
        let geometry = ArmGeometry::new(&poses, self.pan, self.tilt, self.elbow);
        self.reference_rad[..reference_rad.len()].copy_from_slice(reference_rad);
        self.reference_arm_length_m = geometry.arm_length_m();
        Ok(())
    }

    /// `l_A,ref`, the arm length at the reference pose (0.450 m for IRL-1).
    pub fn reference_arm_length_m(&self) -> f64 {
        self.reference_arm_length_m
    }

    /// The joint limits `(min_rad, max_rad)` the estimator treats as stops.
    pub fn joint_limits_rad(&self, joint: usize) -> Option<(f64, f64)> {
        (joint < self.model.dof()).then(|| (self.min_rad[joint], self.max_rad[joint]))
    }

    /// The external torque each joint's spring balances, `k_i (q_i − q_ref,i)` (0 for the
    /// free joint), written into `out_nm`.
    pub fn external_torques_into(
        &self,
        q_rad: &[f64],
        out_nm: &mut [f64],
    ) -> Result<(), EstimatorError> {
        self.model.check_joint_values(q_rad)?;
        if out_nm.len() != q_rad.len() {
            return Err(KinematicsError::WrongLength {
                expected: q_rad.len(),
                got: out_nm.len(),
            }
            .into());
        }
        for (i, out) in out_nm.iter_mut().enumerate() {
            *out = self.stiffness_nm_per_rad[i] * (q_rad[i] - self.reference_rad[i]);
        }
        out_nm[self.tilt] = 0.0;
        Ok(())
    }

    /// The first joint of `q_rad` that rests on a stop, as the reason to refuse the forces:
    /// the tilt first (within [`EstimatorThresholds::tilt_limit_margin_rad`] of a limit), then
    /// the stiff joints from the shoulder outward (within
    /// [`EstimatorThresholds::joint_limit_margin_rad`]). A position past a limit counts.
    /// `q_rad` holds one value per joint (as for [`Estimator::estimate`]); joints past its
    /// end are not checked. (The exact modes read past a stiff joint on its stop, see
    /// [`Estimator::estimate`].)
    pub fn joint_at_limit(&self, q_rad: &[f64]) -> Option<InvalidReason> {
        if self.tilt >= self.model.dof().min(q_rad.len()) {
            return None;
        }
        self.tilt_at_limit(q_rad).or_else(|| {
            let stops = self.stiff_joints_on_stops(q_rad);
            stops.iter().next().and_then(|i| self.limit_of(i, q_rad))
        })
    }

    /// Joint `i` as at its limit, if `q_rad[i]` is within its margin of one (or past it).
    fn limit_of(&self, i: usize, q_rad: &[f64]) -> Option<InvalidReason> {
        let margin = if i == self.tilt {
            self.thresholds.tilt_limit_margin_rad
        } else {
            self.thresholds.joint_limit_margin_rad
        };
        let (lo, hi) = (self.min_rad[i], self.max_rad[i]);
        let q = *q_rad.get(i)?;
        let limit_rad = if q <= lo + margin {
            lo
        } else if q >= hi - margin {
            hi
        } else {
            return None;
        };
        Some(InvalidReason::JointAtLimit {
            joint: i,
            role: self.model.joints()[i].role,
            position_rad: q,
            limit_rad,
        })
    }

    fn tilt_at_limit(&self, q_rad: &[f64]) -> Option<InvalidReason> {
        self.limit_of(self.tilt, q_rad)
    }

    /// The stiff joints of `q_rad` within their margin of a limit.
    fn stiff_joints_on_stops(&self, q_rad: &[f64]) -> JointSet {
        (0..self.model.dof().min(q_rad.len()))
            .filter(|&i| i != self.tilt && self.limit_of(i, q_rad).is_some())
            .fold(JointSet::EMPTY, JointSet::with)
    }

    /// Whether the hand force `f_n` leaves every joint of `stops` resting on its stop: the
    /// stop's reaction `τ_spring − J_v,iᵀ f` must push into the joint's range (up from the
    /// lower limit, down from the upper) or be within the torque of the limit margin,
    /// `k_i · joint_limit_margin_rad`, of zero. The first joint for which it is not, as the
    /// reason to refuse the estimate.
    fn stops_hold(
        &self,
        poses: &ArmPoses,
        f_n: &Vector3<f64>,
        tau_nm: &[f64; MAX_DOF],
        stops: JointSet,
        q_rad: &[f64],
    ) -> Result<(), InvalidReason> {
        self.each_stop(poses, f_n, stops, q_rad, |i, out, external_nm| {
            let into_range = -out * (tau_nm[i] - external_nm);
            let tolerance_nm =
                self.stiffness_nm_per_rad[i] * self.thresholds.joint_limit_margin_rad;
            into_range.is_finite() && into_range >= -tolerance_nm
        })
    }

    /// `ok(i, out, J_v,iᵀ f)` for each joint `i` of `stops` on a stop, `out` being +1 at its
    /// upper limit and −1 at its lower: the first joint for which it is false, as its
    /// [`InvalidReason::JointAtLimit`].
    fn each_stop(
        &self,
        poses: &ArmPoses,
        f_n: &Vector3<f64>,
        stops: JointSet,
        q_rad: &[f64],
        ok: impl Fn(usize, f64, f64) -> bool,
    ) -> Result<(), InvalidReason> {
        let hand = poses.hand_position_m();
        for i in stops.iter() {
            let Some(reason @ InvalidReason::JointAtLimit { limit_rad, .. }) =
                self.limit_of(i, q_rad)
            else {
                continue;
            };
            let out = if limit_rad <= self.min_rad[i] {
                -1.0
            } else {
                1.0
            };
            let external_nm = ArmModel::linear_column(poses, i, &hand).dot(f_n);
            if !ok(i, out, external_nm) {
                return Err(reason);
            }
        }
        Ok(())
    }

    /// Estimates the hand force at measured joint positions `q_rad`, assuming static
    /// equilibrium and perfect gravity compensation. Input errors are `Err`; a joint on a stop
    /// that the mode cannot read past, or a singular pose, is an `Ok` estimate flagged
    /// [`Validity::Invalid`] with zero forces (the moment arms and the least-squares report
    /// are still filled in).
    ///
    /// Stops: the tilt on one is refused in every mode (the force then leaves the admissible
    /// plane), and a stiff joint on one in paper mode. The exact modes leave a stiff joint on
    /// its stop out (its stop carries an unknown share of its torque; the other equations do
    /// not involve that share): least squares solves the remaining springs if two are left,
    /// the closed form needs its pan and elbow (a roll on its stop does not enter it). The
    /// result stands only if each such stop's implied reaction pushes into the joint's range
    /// ([`Conditioning::read_past_stops`] lists the joints read past).
    ///
    /// With too few springs left (two stiff joints on stops, as a hard pull back buckles an
    /// arm onto its pan and roll stops, or one whose reduced system is too ill-conditioned),
    /// least squares gives the springs' **saturated
    /// reading** instead of refusing: every equation kept, each stop's share taken as zero,
    /// so the force the springs carry, the pull's way and less than it
    /// ([`Conditioning::saturated_stops`]; measured on the working grid against its ground
    /// truth: never more than the true planar force, at most 58° from it, 18° for planar
    /// pulls at home; docs/ESTIMATOR.md). A person pulling that hard then still moves the
    /// robot, more slowly than the pull asks, and the arm comes off its stops as it follows.
    pub fn estimate(&self, q_rad: &[f64]) -> Result<ForceEstimate, EstimatorError> {
        let poses = self.model.forward(q_rad)?;
        let mut tau_nm = [0.0; MAX_DOF];
        self.external_torques_into(q_rad, &mut tau_nm[..q_rad.len()])?;
        let geometry = ArmGeometry::new(&poses, self.pan, self.tilt, self.elbow);
        let arm_length_m = geometry.arm_length_m();
        let arm_length_change_m = arm_length_m - self.reference_arm_length_m;
        let min = self.thresholds.min_moment_arm_m;
        let (tau_pan, tau_elbow) = (tau_nm[self.pan], tau_nm[self.elbow]);

        let stops = self.stiff_joints_on_stops(q_rad);
        let first_stop = |joints: JointSet| {
            joints
                .iter()
                .find(|&i| stops.contains(i))
                .and_then(|i| self.limit_of(i, q_rad))
        };
        let mut least_squares = None;
        let mut read_past_stops = JointSet::EMPTY;
        let mut saturated_stops = JointSet::EMPTY;
        let solved = match self.mode {
            EstimatorMode::Paper => match first_stop(stops) {
                Some(reason) => Err(reason),
                None => paper_axial_force_n(
                    self.k_a_n_per_m,
                    arm_length_change_m,
                    self.stiffness_nm_per_rad[self.elbow],
                    tau_pan,
                    &geometry,
                    min,
                )
                .and_then(|f_a| side_force_n(tau_pan, &f_a, &geometry, min).map(|f_s| (f_a, f_s))),
            },
            EstimatorMode::ExactAxial => {
                match first_stop(JointSet::EMPTY.with(self.pan).with(self.elbow)) {
                    Some(reason) => Err(reason),
                    None => {
                        exact_axial_force_n(tau_pan, tau_elbow, &geometry, min).and_then(|f_a| {
                            side_force_n(tau_pan, &f_a, &geometry, min).map(|f_s| (f_a, f_s))
                        })
                    }
                }
                .inspect(|_| read_past_stops = stops)
            }
            EstimatorMode::ExactLeastSquares => {
                let (result, report) = self.solve_least_squares(&poses, &geometry, &tau_nm, stops);
                least_squares = report;
                match result {
                    // Too few springs left off their stops, or too ill-conditioned without
                    // the ones on them: the springs' saturated reading, if it is well posed.
                    Err(reason @ InvalidReason::IllConditioned { .. }) if !stops.is_empty() => {
                        let (all, report) =
                            self.solve_least_squares(&poses, &geometry, &tau_nm, JointSet::EMPTY);
                        // It stands only if it is a hand pressing the arm onto those stops:
                        // for each, `J_v,iᵀ f` and `τ_spring,i` both point out of the range (a
                        // stop can only be pressed; a reading that would pull a joint off it,
                        // or a spring that does not lean on it, is not that).
                        let pressed = |f: &(Vector3<f64>, Vector3<f64>)| {
                            self.each_stop(&poses, &(f.0 + f.1), stops, q_rad, |i, out, ext| {
                                out * ext > 0.0 && out * tau_nm[i] > 0.0
                            })
                        };
                        match all.and_then(|f| pressed(&f).map(|()| f)) {
                            Ok(f) => {
                                least_squares = report;
                                saturated_stops = stops;
                                Ok(f)
                            }
                            Err(_) => Err(first_stop(stops).unwrap_or(reason)),
                        }
                    }
                    Err(reason) => Err(reason),
                    Ok(f) => {
                        read_past_stops = stops;
                        Ok(f)
                    }
                }
            }
        };
        // Each stop read past must hold under the force read.
        let solved = solved.and_then(|(f_a, f_s)| {
            self.stops_hold(&poses, &(f_a + f_s), &tau_nm, read_past_stops, q_rad)
                .map(|()| (f_a, f_s))
        });
        // The tilt on a stop overrides everything: the force leaves the admissible plane.
        let solved = match self.tilt_at_limit(q_rad) {
            Some(reason) => Err(reason),
            None => solved,
        };
        if solved.is_err() {
            read_past_stops = JointSet::EMPTY;
            saturated_stops = JointSet::EMPTY;
        }
        let (validity, axial_force_n, side_force_n) = match solved {
            Ok((f_a, f_s)) if f_a.iter().chain(f_s.iter()).all(|v| v.is_finite()) => {
                (Validity::Valid, f_a, f_s)
            }
            Ok(_) => (
                Validity::Invalid(InvalidReason::DegenerateGeometry),
                Vector3::zeros(),
                Vector3::zeros(),
            ),
            Err(reason) => (
                Validity::Invalid(reason),
                Vector3::zeros(),
                Vector3::zeros(),
            ),
        };
        let hand_force_n = axial_force_n + side_force_n;
        let base_wrench = BaseWrench::from_hand_force(&geometry.r_bh_m, &hand_force_n);
        Ok(ForceEstimate {
            mode: self.mode,
            validity,
            hand_force_n,
            axial_force_n,
            side_force_n,
            base_wrench,
            planar: base_wrench.planar(),
            hand_position_m: geometry.r_bh_m,
            arm_length_m,
            arm_length_change_m,
            shoulder_tilt_rad: q_rad[self.tilt],
            hand_elevation_rad: geometry.hand_elevation_rad(),
            pan_torque_nm: tau_pan,
            pan_lever_m: geometry.pan_lever_m(),
            conditioning: Conditioning {
                pan_moment_arm_m: geometry.pan_moment_arm_m(),
                elbow_moment_arm_m: geometry.elbow_moment_arm_m(),
                elbow_side_moment_arm_m: geometry.elbow_side_moment_arm_m(),
                least_squares,
                read_past_stops,
                saturated_stops,
            },
        })
    }

    /// Damped least squares of `J_v,iᵀ (a û_A + s û_S) = τ_i` over the stiff joints not in
    /// `left_out` (fewer than two left: ill conditioned, σ_min 0).
    #[allow(clippy::type_complexity)]
    fn solve_least_squares(
        &self,
        poses: &ArmPoses,
        geometry: &ArmGeometry,
        tau_nm: &[f64; MAX_DOF],
        left_out: JointSet,
    ) -> (
        Result<(Vector3<f64>, Vector3<f64>), InvalidReason>,
        Option<LeastSquaresReport>,
    ) {
        let Some((u1, u2)) = geometry.admissible_basis() else {
            return (Err(InvalidReason::DegenerateGeometry), None);
        };
        let hand = poses.hand_position_m();
        let mut rows = [(Vector2::zeros(), 0.0); MAX_DOF];
        let mut normal = Matrix2::zeros();
        let mut rhs = Vector2::zeros();
        for (i, row) in rows.iter_mut().enumerate().take(self.model.dof()) {
            if i == self.tilt || left_out.contains(i) {
                continue;
            }
            let column = ArmModel::linear_column(poses, i, &hand);
            let m = Vector2::new(column.dot(&u1), column.dot(&u2));
            normal += m * m.transpose();
            rhs += m * tau_nm[i];
            *row = (m, tau_nm[i]);
        }
        let (sigma_min_m, sigma_max_m) = singular_values_2x2(&normal);
        let onset = self.thresholds.damping_onset_m;
        let damping2 = (onset * onset - sigma_min_m * sigma_min_m).max(0.0);
        let damped = normal + Matrix2::identity() * damping2;
        let x = damped.try_inverse().map(|inv| inv * rhs);
        let residual_nm = x.map_or(0.0, |x| {
            rows.iter()
                .map(|(m, t)| (m.dot(&x) - t).powi(2))
                .sum::<f64>()
                .sqrt()
        });
        let report = LeastSquaresReport {
            sigma_min_m,
            sigma_max_m,
            damping_m: damping2.sqrt(),
            residual_nm: if residual_nm.is_finite() {
                residual_nm
            } else {
                0.0
            },
        };
        let result = match x {
            _ if sigma_min_m < self.thresholds.min_moment_arm_m => {
                Err(InvalidReason::IllConditioned { sigma_min_m })
            }
            Some(x) => Ok((u1 * x.x, u2 * x.y)),
            None => Err(InvalidReason::IllConditioned { sigma_min_m }),
        };
        (result, Some(report))
    }
}

/// Singular values `(σ_min, σ_max)` of a matrix `M` from its normal matrix `MᵀM` (2 × 2,
/// symmetric, positive semi-definite): the square roots of its eigenvalues.
fn singular_values_2x2(normal: &Matrix2<f64>) -> (f64, f64) {
    let half_trace = 0.5 * (normal[(0, 0)] + normal[(1, 1)]);
    let half_diff = 0.5 * (normal[(0, 0)] - normal[(1, 1)]);
    let spread = half_diff.hypot(normal[(0, 1)]);
    let lo = (half_trace - spread).max(0.0);
    let hi = (half_trace + spread).max(0.0);
    (lo.sqrt(), hi.sqrt())
}

#[cfg(test)]
mod tests;

//! Force estimation from the deflections of a compliant arm's joint springs (paper section
//! II, with the corrections of DESIGN §4).
//!
//! # Model
//!
//! Each stiff joint `i` is an impedance-controlled torsion spring (see [`crate::impedance`]),
//! so in static equilibrium under a force `f_H` at the hand `{H}` (no hand torque: the paper
//! estimates three unknowns, not six) its deflection measures the external torque
//!
//! ```text
//! τ_i = k_i (q_i − q_ref,i) = (J_v,i)ᵀ f_H = ((r_iH × f_H) · Z_i),
//! ```
//!
//! with `r_iH` from joint `i`'s axis to `{H}` and `Z_i` its axis, all in `{B}`. Paper
//! numbering: joint 1 = shoulder pan (stiff), joint 2 = shoulder tilt (free, `k2 = 0`),
//! joint 3 = elbow (stiff). On IRL-1 the elbow is the fourth joint (its `k4`, `θ4` play the
//! role of `k3`, `θ3`) and the shoulder roll between them is kept stiff so that the elbow axis
//! stays parallel to the tilt axis; joints are picked by their [`JointRole`].
//!
//! 1. **Zero moment about the free joint.** The tilt joint cannot hold a moment, so
//!    `(r_2H × f_H) · Z2 = 0` (eq. 1 as printed, `r_2H × f_H = 0`, is too strong): `f_H` lies
//!    in the plane spanned by `r̂_2H` and `Z2`, `f_H = f_A + f_S` (eq. 5) with `f_A ∥ r̂_2H`
//!    (stretches the arm) and `f_S ∥ Z3 ∥ Z2` (swings it about the pan axis).
//! 2. **Axial part.** The paper's virtual spring (eqs. 3-4):
//!    `f_A = k_A Δl_A r̂_2H`, `l_A = |r_2H|`, `Δl_A = l_A − l_A,ref`
//!    ([`virtual_spring_force_n`]). The exact static value comes from the elbow spring (eq. 2):
//!    since `(r_3H × Z3) · Z3 = 0`, only `f_A` loads the elbow and
//!    `|f_A| = τ3 / ((r_3H × r̂_2H) · Z3)`, sign kept ([`exact_axial_force_n`]).
//! 3. **Side part.** Eq. 6, `(r_1H × (f_A + s Ẑ3)) · Z1 = k1 Δθ1`, solved for `s` (eq. 7 as
//!    printed drops the signs and the division by the moment arm):
//!    `s = (k1 Δθ1 − (r_1H × f_A) · Z1) / ((r_1H × Z3) · Z1)`, `f_S = s Ẑ3`
//!    ([`side_force_n`]). The moment arm `(r_1H × Z3) · Z1` is minus the hand's distance
//!    ahead of the pan axis measured across `Z3`; it vanishes when the arm points straight up
//!    or down, where the estimate is flagged invalid instead of dividing by ~0.
//! 4. **Base wrench** (eq. 8): `f_B = f_H`, `τ_B = r_BH × f_H`; a planar base uses only
//!    `f_Bx`, `f_By`, `τ_Bz` ([`BaseWrench`]).
//!
//! # Modes
//!
//! - [`EstimatorMode::Paper`] (default): virtual spring for `f_A`, then the signed eq. 7.
//! - [`EstimatorMode::ExactAxial`]: the 3-DOF closed forms, exact `f_A` from the elbow torque,
//!   then eq. 7. Exact for the paper's 3-DOF arm; on IRL-1 it ignores the roll joint.
//! - [`EstimatorMode::ExactLeastSquares`]: the general form. Write `f = a u1 + b u2` with
//!   `u1 = r̂_2H` and `u2` the unit part of `Z2` orthogonal to `u1`, which satisfies the
//!   free joint's constraint `J_v,2ᵀ f = 0` by construction, and solve the stiff joints'
//!   equations `J_v,iᵀ f = τ_i` for `(a, b)` in (damped) least squares. On the 3-DOF arm this
//!   is two equations in two unknowns and reproduces the closed forms; on IRL-1 the roll
//!   joint adds a third equation (a side force twists the upper arm), so the solution stays
//!   exact when the roll joint deflects. The singular values of the 2-column system (metres,
//!   the effective moment arms) are reported; below [`EstimatorThresholds::damping_onset_m`]
//!   a damping `λ² = onset² − σ_min²` fades the estimate smoothly, and below
//!   [`EstimatorThresholds::min_moment_arm_m`] the estimate is flagged invalid.
//!
//! # Scale of the paper's virtual spring
//!
//! A true axial force `a r̂_2H` loads the elbow with `τ3 = a m`, where
//! `m = (r_3H × r̂_2H) · Z3 = ∂l_A/∂θ3 = −L2 L3 sin θ3 / l_A` (virtual work: the elbow moves
//! the hand radially at that rate). The spring deflects by `Δθ3 = a m / k3`, which changes
//! the arm length by `Δl_A ≈ m Δθ3 = a m² / k3`, so for small forces the paper's estimate is
//!
//! ```text
//! |f_A,paper| / |f_A,true| = k_A m² / k3 = k_A (L2 L3 sin θ3 / l_A)² / k3,
//! ```
//!
//! about 0.355 for IRL-1 at home (`k_A = 150 N/m`, `k3 = 5 N·m/rad`, `L2 = L3 = 0.25 m`,
//! `θ3 = 0.9 rad`, `l_A = 0.450 m`, `m = 0.109 m`): paper mode reads an axial pull at about a
//! third of its size, and the ratio grows as the elbow bends (0.87 at `θ3 = 1.5 rad`). The
//! paper's gains `k_f`, `k_τ` were tuned by hand on top of this scale. `k_A = k3 / m²`
//! (≈ 423 N/m at home) would make paper mode agree with the exact one to first order. When
//! the axial part is exact, eq. 7 (corrected) gives the exact side part on the 3-DOF arm.

use crate::guidance::{ArmGuidanceInput, PlanarWrench};
use crate::kinematics::{ArmModel, ArmPoses, KinematicsError, MAX_DOF};
use handguide_protocol::robot::{ArmDescription, GuidanceParams, JointRole};
use nalgebra::{Matrix2, Unit, Vector2, Vector3};

/// Which estimate of the hand force to compute.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum EstimatorMode {
    /// The paper's virtual spring for `f_A` (eqs. 3-4), then eq. 7 (signed) for `f_S`.
    #[default]
    Paper,
    /// The exact 3-DOF closed form for `f_A` from the elbow torque (eq. 2), then eq. 7.
    ExactAxial,
    /// The general exact static solution: least squares over every stiff joint with the free
    /// joint's zero-moment constraint built in.
    ExactLeastSquares,
}

/// Guards against dividing by vanishing moment arms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorThresholds {
    /// Smallest usable moment arm or singular value; below it the estimate is invalid.
    pub min_moment_arm_m: f64,
    /// Least-squares damping starts when the smallest singular value falls below this.
    pub damping_onset_m: f64,
}

impl Default for EstimatorThresholds {
    /// 1 cm and 2 cm: on IRL-1 the pan moment arm at home is 0.45 m and the elbow's 0.11 m.
    fn default() -> Self {
        Self {
            min_moment_arm_m: 0.01,
            damping_onset_m: 0.02,
        }
    }
}

/// Why an estimate carries no force.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum InvalidReason {
    /// `(r_1H × Z3) · Z1` is too small: the arm points (nearly) straight up or down, so the
    /// pan spring cannot tell the side force.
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
    /// The least-squares system is (nearly) rank deficient.
    #[error("least-squares system is ill conditioned (smallest singular value {sigma_min_m} m)")]
    IllConditioned {
        /// Its smallest singular value.
        sigma_min_m: f64,
    },
    /// `r_2H` vanishes or is parallel to the tilt axis: no admissible plane.
    #[error("degenerate arm geometry: r_2H is zero or along the tilt axis")]
    DegenerateGeometry,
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
    /// Root-sum-square torque residual `|M x − τ|` (0 for a consistent, undamped solve).
    pub residual_nm: f64,
}

/// The moment arms the closed forms divide by, and the least-squares report if that mode ran.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conditioning {
    /// `(r_1H × Z3) · Z1`: the pan moment arm of the side force (eq. 7's denominator).
    pub pan_moment_arm_m: f64,
    /// `(r_3H × r̂_2H) · Z3`: the elbow moment arm of the axial force (eq. 2 solved).
    pub elbow_moment_arm_m: f64,
    /// Present in [`EstimatorMode::ExactLeastSquares`].
    pub least_squares: Option<LeastSquaresReport>,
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

    /// `l_A = |r_2H|` (eq. 3).
    pub fn arm_length_m(&self) -> f64 {
        self.r_2h_m.norm()
    }

    /// `r̂_2H`, if `r_2H` is not (nearly) zero.
    pub fn arm_direction(&self) -> Option<Unit<Vector3<f64>>> {
        Unit::try_new(self.r_2h_m, 1e-9)
    }

    /// `(r_1H × Z3) · Z1`, the pan moment arm of a unit force along `Z3` (eq. 7's divisor).
    pub fn pan_moment_arm_m(&self) -> f64 {
        self.r_1h_m.cross(&self.z3).dot(&self.z1)
    }

    /// `(r_3H × r̂_2H) · Z3`, the elbow moment arm of a unit axial force (0 if `r_2H` = 0).
    pub fn elbow_moment_arm_m(&self) -> f64 {
        self.arm_direction()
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

/// The exact axial force from the elbow's external torque (eq. 2 solved):
/// `f_A = τ3 / ((r_3H × r̂_2H) · Z3) r̂_2H`, sign kept.
///
/// `elbow_torque_nm` is the external torque the elbow spring balances, `k3 (θ3 − θ3,ref)`.
/// Refused when the moment arm is below `min_moment_arm_m` (arm nearly straight).
///
/// ```
/// use handguide_control::estimator::{exact_axial_force_n, ArmGeometry};
/// use nalgebra::{Unit, Vector3};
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
/// let f = exact_axial_force_n(-0.1768, &g, 0.01).unwrap();
/// assert!((f.norm() - 1.0).abs() < 1e-3 && f.x > 0.0);
/// ```
pub fn exact_axial_force_n(
    elbow_torque_nm: f64,
    geometry: &ArmGeometry,
    min_moment_arm_m: f64,
) -> Result<Vector3<f64>, InvalidReason> {
    let u = geometry
        .arm_direction()
        .ok_or(InvalidReason::DegenerateGeometry)?;
    let moment_arm_m = geometry.elbow_moment_arm_m();
    if moment_arm_m.abs() < min_moment_arm_m {
        return Err(InvalidReason::ElbowMomentArmTooSmall { moment_arm_m });
    }
    Ok(u.into_inner() * (elbow_torque_nm / moment_arm_m))
}

/// The side force from the pan joint's external torque (eqs. 6-7, signed and divided by the
/// moment arm): `f_S = s Ẑ3`, `s = (τ1 − (r_1H × f_A) · Z1) / ((r_1H × Z3) · Z1)`.
///
/// `pan_torque_nm` is the external torque the pan spring balances, `k1 (θ1 − θ1,ref)`.
/// Refused when the moment arm is below `min_moment_arm_m` (arm nearly vertical).
///
/// ```
/// use handguide_control::estimator::{side_force_n, ArmGeometry};
/// use nalgebra::Vector3;
///
/// // Arm straight ahead (x), elbow axis -y: a force along -y pans the hand clockwise.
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
    let moment_arm_m = geometry.pan_moment_arm_m();
    if moment_arm_m.abs() < min_moment_arm_m {
        return Err(InvalidReason::PanMomentArmTooSmall { moment_arm_m });
    }
    let axial_moment_nm = geometry.r_1h_m.cross(axial_force_n).dot(&geometry.z1);
    let s = (pan_torque_nm - axial_moment_nm) / moment_arm_m;
    Ok(geometry.z3.into_inner() * s)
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
    /// `f_S`, the part across the arm (along `Z3`, or the admissible direction orthogonal to
    /// `r̂_2H` in least squares).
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
    /// counter-clockwise seen from above. Valid even when the forces are not.
    pub pan_torque_nm: f64,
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
    /// A singular pose is not a fault: the joint readings are good, only the force is
    /// unobservable. So an estimate flagged [`Validity::Invalid`] still goes to guidance as a
    /// *valid* input with a zero wrench, which commands no translation, and with the tilt
    /// angle and pan torque, which on-the-spot rotation needs precisely when the arm is raised
    /// toward vertical (where paper mode's pan moment arm vanishes). Faulted readings never
    /// get here: [`Estimator::estimate`] returns `Err` and the caller sends
    /// [`ArmGuidanceInput::INVALID`].
    pub fn guidance_input(&self) -> ArmGuidanceInput {
        ArmGuidanceInput {
            wrench: self.planar,
            shoulder_tilt_rad: self.shoulder_tilt_rad,
            pan_torque_nm: self.pan_torque_nm,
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
/// use handguide_control::estimator::{Estimator, EstimatorMode};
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
    reference_arm_length_m: f64,
    pan: usize,
    tilt: usize,
    elbow: usize,
}

impl Estimator {
    /// An estimator for `arm`, with the description's stiffnesses and rest angles and
    /// `params.k_a_n_per_m`, in [`EstimatorMode::Paper`].
    pub fn new(
        arm: &ArmDescription,
        gravity_mps2: f64,
        params: &GuidanceParams,
    ) -> Result<Self, EstimatorError> {
        Self::from_model(ArmModel::new(arm, gravity_mps2)?, params.k_a_n_per_m)
    }

    /// An estimator over an existing model.
    pub fn from_model(model: ArmModel, k_a_n_per_m: f64) -> Result<Self, EstimatorError> {
        let role = |r| model.joint_index(r).ok_or(EstimatorError::MissingRole(r));
        let (pan, tilt, elbow) = (
            role(JointRole::Pan)?,
            role(JointRole::Tilt)?,
            role(JointRole::Elbow)?,
        );
        let mut stiffness_nm_per_rad = [0.0; MAX_DOF];
        let mut reference_rad = [0.0; MAX_DOF];
        for (i, j) in model.joints().iter().enumerate() {
            stiffness_nm_per_rad[i] = j.impedance.stiffness_nm_per_rad;
            reference_rad[i] = j.impedance.neutral_rad;
        }
        let mut est = Self {
            model,
            mode: EstimatorMode::default(),
            k_a_n_per_m: 0.0,
            thresholds: EstimatorThresholds::default(),
            stiffness_nm_per_rad,
            reference_rad,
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

    /// The singularity guards.
    pub fn thresholds(&self) -> EstimatorThresholds {
        self.thresholds
    }

    /// Sets the singularity guards (finite, `0 < min_moment_arm_m <= damping_onset_m`).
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

    /// Estimates the hand force at measured joint positions `q_rad`, assuming static
    /// equilibrium and perfect gravity compensation. Input errors are `Err`; a singular pose
    /// is an `Ok` estimate flagged [`Validity::Invalid`] with zero forces.
    pub fn estimate(&self, q_rad: &[f64]) -> Result<ForceEstimate, EstimatorError> {
        let poses = self.model.forward(q_rad)?;
        let mut tau_nm = [0.0; MAX_DOF];
        self.external_torques_into(q_rad, &mut tau_nm[..q_rad.len()])?;
        let geometry = ArmGeometry::new(&poses, self.pan, self.tilt, self.elbow);
        let arm_length_m = geometry.arm_length_m();
        let arm_length_change_m = arm_length_m - self.reference_arm_length_m;
        let min = self.thresholds.min_moment_arm_m;

        let mut least_squares = None;
        let solved = match self.mode {
            EstimatorMode::Paper => {
                let f_a = virtual_spring_force_n(
                    self.k_a_n_per_m,
                    arm_length_m,
                    self.reference_arm_length_m,
                    &geometry.r_2h_m,
                );
                side_force_n(tau_nm[self.pan], &f_a, &geometry, min).map(|f_s| (f_a, f_s))
            }
            EstimatorMode::ExactAxial => exact_axial_force_n(tau_nm[self.elbow], &geometry, min)
                .and_then(|f_a| {
                    side_force_n(tau_nm[self.pan], &f_a, &geometry, min).map(|f_s| (f_a, f_s))
                }),
            EstimatorMode::ExactLeastSquares => {
                let (result, report) = self.solve_least_squares(&poses, &geometry, &tau_nm);
                least_squares = report;
                result
            }
        };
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
            pan_torque_nm: tau_nm[self.pan],
            conditioning: Conditioning {
                pan_moment_arm_m: geometry.pan_moment_arm_m(),
                elbow_moment_arm_m: geometry.elbow_moment_arm_m(),
                least_squares,
            },
        })
    }

    /// The admissible-plane basis `u1 = r̂_2H`, `u2 = unit(Z2 − (Z2·u1) u1)`.
    fn admissible_basis(geometry: &ArmGeometry) -> Option<(Vector3<f64>, Vector3<f64>)> {
        let u1 = geometry.arm_direction()?.into_inner();
        let z2 = geometry.z2.into_inner();
        let u2 = Unit::try_new(z2 - u1 * z2.dot(&u1), 1e-9)?.into_inner();
        Some((u1, u2))
    }

    /// Damped least squares of `J_v,iᵀ (a u1 + b u2) = τ_i` over the stiff joints.
    #[allow(clippy::type_complexity)]
    fn solve_least_squares(
        &self,
        poses: &ArmPoses,
        geometry: &ArmGeometry,
        tau_nm: &[f64; MAX_DOF],
    ) -> (
        Result<(Vector3<f64>, Vector3<f64>), InvalidReason>,
        Option<LeastSquaresReport>,
    ) {
        let Some((u1, u2)) = Self::admissible_basis(geometry) else {
            return (Err(InvalidReason::DegenerateGeometry), None);
        };
        let hand = poses.hand_position_m();
        let mut rows = [(Vector2::zeros(), 0.0); MAX_DOF];
        let mut normal = Matrix2::zeros();
        let mut rhs = Vector2::zeros();
        for (i, row) in rows.iter_mut().enumerate().take(self.model.dof()) {
            if i == self.tilt {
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
mod tests {
    //! Ground truth here never re-types the estimator's formulas: a known force `f` is applied
    //! at the hand, the joint torques come from the Jacobian transpose `J_vᵀ f`
    //! ([`ArmModel::hand_jacobian`], itself checked against finite differences of the forward
    //! kinematics), and the spring references are set so that the arm is in static
    //! equilibrium at the measured pose: `q_ref = q − J_vᵀ f / k` on the stiff joints.

    use super::*;
    use handguide_protocol::robot::{
        DhRow, JointDescription, JointImpedance, JointLimits, LinkInertial, Mount,
        RobotDescription, ToolDescription,
    };
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::f64::consts::FRAC_PI_2;

    const HOME: [f64; 4] = [0.0, -0.45, 0.0, 0.9];

    fn irl1(side_left: bool) -> Estimator {
        let robot = RobotDescription::irl1();
        let arm = if side_left {
            &robot.arms.left
        } else {
            &robot.arms.right
        };
        Estimator::new(arm, robot.gravity_mps2, &robot.guidance).unwrap()
    }

    fn joint(name: &str, role: JointRole, dh: DhRow, k: f64, neutral: f64) -> JointDescription {
        JointDescription {
            name: name.into(),
            role,
            dh,
            limits: JointLimits {
                min_rad: -3.0,
                max_rad: 3.0,
                max_velocity_radps: 3.0,
                max_torque_nm: 20.0,
            },
            link: LinkInertial {
                mass_kg: 0.5,
                com_m: [0.1, 0.0, 0.0],
                inertia_kgm2: [1e-3; 6],
            },
            impedance: JointImpedance {
                stiffness_nm_per_rad: k,
                damping_nms_per_rad: 0.1,
                neutral_rad: neutral,
            },
            can_node: 1,
        }
    }

    /// The paper's 3-DOF arm of Fig. 2 / Table I: L1 = 0.08 m, L2 = 0.30 m, L3 = 0.25 m,
    /// k1 = 10, k3 = 5 (Table II), mounted 1 m up and 0.2 m to the left.
    fn three_dof() -> Estimator {
        let row = |alpha_rad, a_m, d_m| DhRow {
            alpha_rad,
            a_m,
            d_m,
            theta_offset_rad: 0.0,
        };
        let arm = ArmDescription {
            base_from_arm0: Mount {
                xyz_m: [0.05, 0.2, 1.0],
                rpy_rad: [0.0, 0.0, 0.0],
            },
            joints: vec![
                joint("pan", JointRole::Pan, row(0.0, 0.0, 0.0), 10.0, 0.0),
                joint("tilt", JointRole::Tilt, row(FRAC_PI_2, 0.0, 0.08), 0.0, 0.0),
                joint("elbow", JointRole::Elbow, row(0.0, 0.30, 0.0), 5.0, 0.9),
            ],
            tool: ToolDescription {
                alpha_rad: 0.0,
                a_m: 0.25,
                d_m: 0.0,
                gripper_mass_kg: 0.3,
            },
        };
        Estimator::from_model(ArmModel::new(&arm, 9.81).unwrap(), 150.0).unwrap()
    }

    /// Joint torques of a hand force by the Jacobian transpose (the independent path).
    fn joint_torques(est: &Estimator, q: &[f64], f: &Vector3<f64>) -> Vec<f64> {
        let poses = est.model().forward(q).unwrap();
        let jac = est.model().hand_jacobian(&poses);
        (jac.linear.transpose() * f).iter().copied().collect()
    }

    /// The references that put the arm in static equilibrium at `q` under `f`.
    fn equilibrium_reference(est: &Estimator, q: &[f64], f: &Vector3<f64>) -> Vec<f64> {
        let tau = joint_torques(est, q, f);
        let tilt = est.model().joint_index(JointRole::Tilt).unwrap();
        assert!(
            tau[tilt].abs() < 1e-12,
            "test force is not admissible: {}",
            tau[tilt]
        );
        (0..q.len())
            .map(|i| {
                if i == tilt {
                    q[i]
                } else {
                    q[i] - tau[i] / est.stiffness_nm_per_rad()[i]
                }
            })
            .collect()
    }

    /// A force with no moment about the tilt axis: `v` minus its part along the tilt joint's
    /// Jacobian column `Z2 × r_2H` (the zero-moment condition itself, not the estimator's basis).
    fn admissible(est: &Estimator, q: &[f64], v: Vector3<f64>) -> Vector3<f64> {
        let poses = est.model().forward(q).unwrap();
        let tilt = est.model().joint_index(JointRole::Tilt).unwrap();
        let c = est
            .model()
            .hand_jacobian(&poses)
            .linear
            .column(tilt)
            .normalize();
        v - c * c.dot(&v)
    }

    fn relative_error(estimate: &Vector3<f64>, truth: &Vector3<f64>) -> f64 {
        (estimate - truth).norm() / truth.norm()
    }

    /// Runs `mode` at `n` random equilibria of `est` with poses from `pose`; returns the
    /// worst relative error and how many samples were well conditioned.
    fn random_equilibria(
        est: &mut Estimator,
        mode: EstimatorMode,
        seed: u64,
        n: usize,
        mut pose: impl FnMut(&mut ChaCha8Rng) -> Vec<f64>,
    ) -> (f64, usize) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        est.set_mode(mode);
        let mut worst: f64 = 0.0;
        let mut used = 0;
        for _ in 0..n {
            let q = pose(&mut rng);
            let v = Vector3::new(
                rng.random_range(-30.0..30.0),
                rng.random_range(-30.0..30.0),
                rng.random_range(-30.0..30.0),
            );
            let f = admissible(est, &q, v);
            if f.norm() < 1.0 {
                continue;
            }
            est.set_reference_rad(&equilibrium_reference(est, &q, &f))
                .unwrap();
            let e = est.estimate(&q).unwrap();
            let damped = e
                .conditioning
                .least_squares
                .is_some_and(|r| r.damping_m > 0.0);
            if !e.is_valid() || damped {
                continue;
            }
            used += 1;
            worst = worst.max(relative_error(&e.hand_force_n, &f));
            // The components add up and are orthogonal (f_A along r_2H, f_S across it).
            assert!((e.axial_force_n + e.side_force_n - e.hand_force_n).norm() < 1e-9);
            assert!(e.axial_force_n.dot(&e.side_force_n).abs() < 1e-6 * f.norm_squared());
        }
        (worst, used)
    }

    fn three_dof_pose(rng: &mut ChaCha8Rng) -> Vec<f64> {
        // Both elbow bend directions: the sign of the moment arm must be kept.
        let bend: f64 = rng.random_range(0.2..2.6);
        let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        vec![
            rng.random_range(-1.2..1.2),
            rng.random_range(-1.4..1.4),
            sign * bend,
        ]
    }

    fn irl1_pose(rng: &mut ChaCha8Rng) -> Vec<f64> {
        vec![
            rng.random_range(-1.2..1.2),
            rng.random_range(-1.4..1.4),
            rng.random_range(-0.8..0.8),
            rng.random_range(0.3..2.2),
        ]
    }

    #[test]
    fn three_dof_exact_modes_recover_the_applied_force() {
        let mut est = three_dof();
        for mode in [EstimatorMode::ExactAxial, EstimatorMode::ExactLeastSquares] {
            let (worst, used) = random_equilibria(&mut est, mode, 11, 2000, three_dof_pose);
            eprintln!("3-DOF {mode:?}: worst relative error {worst:.2e} over {used} poses");
            assert!(used > 1800, "{used}");
            assert!(worst < 1e-6, "{mode:?}: {worst}");
        }
    }

    #[test]
    fn irl1_least_squares_recovers_the_force_with_roll_deflected() {
        for left in [true, false] {
            let mut est = irl1(left);
            let (worst, used) = random_equilibria(
                &mut est,
                EstimatorMode::ExactLeastSquares,
                23,
                2000,
                irl1_pose,
            );
            eprintln!(
                "IRL-1 (left={left}) least squares: worst relative error {worst:.2e} over {used} poses"
            );
            assert!(used > 1800, "{used}");
            assert!(worst < 1e-6, "{worst}");
        }
    }

    #[test]
    fn irl1_least_squares_deflects_roll_for_side_forces_and_stays_consistent() {
        // A side force twists the upper arm: the roll spring deflects, and the 3-row
        // least-squares system stays consistent (zero residual) at equilibrium.
        let mut est = irl1(true);
        est.set_mode(EstimatorMode::ExactLeastSquares);
        let f = admissible(&est, &HOME, Vector3::new(0.0, 10.0, 0.0));
        let reference = equilibrium_reference(&est, &HOME, &f);
        assert!(
            (reference[2] - HOME[2]).abs() > 0.1,
            "roll deflection {}",
            HOME[2] - reference[2]
        );
        est.set_reference_rad(&reference).unwrap();
        let e = est.estimate(&HOME).unwrap();
        let ls = e.conditioning.least_squares.unwrap();
        assert!(ls.residual_nm < 1e-12 && ls.damping_m == 0.0);
        assert!(ls.sigma_min_m > 0.05, "{ls:?}");
        assert!(relative_error(&e.hand_force_n, &f) < 1e-12);
    }

    #[test]
    fn three_dof_closed_forms_equal_least_squares() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut est = three_dof();
        for _ in 0..200 {
            let q = three_dof_pose(&mut rng);
            let f = admissible(&est, &q, Vector3::new(3.0, -7.0, 2.0));
            est.set_reference_rad(&equilibrium_reference(&est, &q, &f))
                .unwrap();
            est.set_mode(EstimatorMode::ExactAxial);
            let a = est.estimate(&q).unwrap();
            est.set_mode(EstimatorMode::ExactLeastSquares);
            let b = est.estimate(&q).unwrap();
            if a.is_valid() && b.conditioning.least_squares.unwrap().damping_m == 0.0 {
                assert!((a.hand_force_n - b.hand_force_n).norm() < 1e-9);
                assert!((a.axial_force_n - b.axial_force_n).norm() < 1e-9);
            }
        }
    }

    #[test]
    fn corrected_eq7_gives_the_exact_side_force_when_f_a_is_exact() {
        // Decompose a known force on the 3-DOF arm into its r̂_2H and Z3 parts (Z3 ∥ Z2 there),
        // feed the true f_A and the pan torque from Jᵀf to eq. 7: f_S comes out exact.
        let est = three_dof();
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        let mut worst: f64 = 0.0;
        for _ in 0..1000 {
            let q = three_dof_pose(&mut rng);
            let poses = est.model().forward(&q).unwrap();
            let geometry = ArmGeometry::new(&poses, 0, 1, 2);
            let u = geometry.arm_direction().unwrap().into_inner();
            let (a, b) = (rng.random_range(-20.0..20.0), rng.random_range(-20.0..20.0));
            let f_a = u * a;
            let f_s = geometry.z3.into_inner() * b;
            let tau = joint_torques(&est, &q, &(f_a + f_s));
            if let Ok(estimate) = side_force_n(tau[0], &f_a, &geometry, 0.01) {
                worst = worst.max((estimate - f_s).norm() / (1.0 + b.abs()));
            }
        }
        eprintln!("eq. 7 corrected: worst error {worst:.2e} (relative to 1 N + |b|)");
        assert!(worst < 1e-9);
    }

    /// Static equilibrium under a force field `force(poses)` with the references fixed at
    /// the rest pose and the tilt held at `tilt` (the person holds the arm at that height):
    /// fixed-point iteration `q = q_ref + J(q)ᵀ f(q) / k` on the stiff joints.
    fn settle(
        est: &Estimator,
        tilt: f64,
        force: impl Fn(&Estimator, &[f64]) -> Vector3<f64>,
    ) -> (Vec<f64>, Vector3<f64>) {
        let reference = est.reference_rad().to_vec();
        let mut q = reference.clone();
        q[1] = tilt;
        for _ in 0..500 {
            let f = force(est, &q);
            let tau = joint_torques(est, &q, &f);
            let next: Vec<f64> = (0..q.len())
                .map(|i| {
                    if i == 1 {
                        tilt
                    } else {
                        reference[i] + tau[i] / est.stiffness_nm_per_rad()[i]
                    }
                })
                .collect();
            let step = next
                .iter()
                .zip(&q)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            q = next;
            if step < 1e-15 {
                break;
            }
        }
        let f = force(est, &q);
        let tau = joint_torques(est, &q, &f);
        for i in [0, 2, 3] {
            let spring = est.stiffness_nm_per_rad()[i] * (q[i] - reference[i]);
            assert!((spring - tau[i]).abs() < 1e-10, "not settled: joint {i}");
        }
        (q, f)
    }

    #[test]
    fn paper_mode_scale_matches_the_documented_ratio() {
        // A small pull along the arm at IRL-1's home pose.
        let est = irl1(true);
        let axial = |est: &Estimator, q: &[f64]| {
            let poses = est.model().forward(q).unwrap();
            let r = poses.hand_position_m() - poses.joint_origin_m(1);
            r.normalize() * 0.1
        };
        let (q, f) = settle(&est, HOME[1], axial);
        let e = est.estimate(&q).unwrap();
        let ratio = e.axial_force_n.norm() / f.norm();
        // Prediction from the module docs: k_A (L2 L3 sin θ3 / l_A)² / k3.
        let (l2, l3, theta3) = (0.25_f64, 0.25_f64, 0.9_f64);
        let l_a = (l2 * l2 + l3 * l3 + 2.0 * l2 * l3 * theta3.cos()).sqrt();
        let predicted = 150.0 * (l2 * l3 * theta3.sin() / l_a).powi(2) / 5.0;
        eprintln!("paper-mode |f_A| ratio at home: measured {ratio:.4}, predicted {predicted:.4}");
        assert!(
            (ratio - predicted).abs() < 0.005 * predicted,
            "{ratio} vs {predicted}"
        );
        assert!((ratio - 0.355).abs() < 0.01);
        // Same direction as the pull.
        assert!(e.axial_force_n.dot(&f) > 0.0);
    }

    /// The pull a person's hand actually loads the arm with when they pull along `v`: the
    /// part with a moment about the free tilt joint only swings the arm, so the springs see
    /// the admissible projection.
    fn pull(v: Vector3<f64>) -> impl Fn(&Estimator, &[f64]) -> Vector3<f64> {
        move |est, q| admissible(est, q, v)
    }

    const MODES: [EstimatorMode; 3] = [
        EstimatorMode::Paper,
        EstimatorMode::ExactAxial,
        EstimatorMode::ExactLeastSquares,
    ];

    #[test]
    fn pulling_one_gripper_forward_yaws_the_base_toward_that_side() {
        // DESIGN §4.7: like a cart on castors; left hand pulled forward → forward and clockwise.
        for mode in MODES {
            let mut taus = [0.0; 2];
            for (k, left) in [true, false].into_iter().enumerate() {
                let mut est = irl1(left);
                est.set_mode(mode);
                let (q, _) = settle(&est, HOME[1], pull(Vector3::new(5.0, 0.0, 0.0)));
                let e = est.estimate(&q).unwrap();
                assert!(e.is_valid(), "{mode:?}");
                assert!(e.planar.fx_n > 0.5, "{mode:?}: fx {}", e.planar.fx_n);
                taus[k] = e.planar.tau_z_nm;
            }
            assert!(taus[0] < -0.1, "{mode:?}: left τz {}", taus[0]);
            assert!(taus[1] > 0.1, "{mode:?}: right τz {}", taus[1]);
            // Equal pulls on both arms go straight.
            assert!(
                (taus[0] + taus[1]).abs() < 1e-9 * taus[0].abs(),
                "{mode:?}: {taus:?}"
            );
        }
    }

    #[test]
    fn exact_modes_report_the_true_forward_pull_at_home() {
        // The pull deflects the pan a little, which gives it a small side component that
        // twists the roll joint: least squares accounts for that, the 3-DOF closed forms
        // (which ignore the roll) are off by a fraction of a percent.
        for (mode, tolerance) in [
            (EstimatorMode::ExactAxial, 1e-2),
            (EstimatorMode::ExactLeastSquares, 1e-9),
        ] {
            let mut est = irl1(true);
            est.set_mode(mode);
            let (q, f) = settle(&est, HOME[1], pull(Vector3::new(5.0, 0.0, 0.0)));
            let e = est.estimate(&q).unwrap();
            let error = relative_error(&e.hand_force_n, &f);
            eprintln!("{mode:?}: forward pull at home, relative error {error:.2e}");
            assert!(error < tolerance, "{mode:?}: {error}");
            let truth = BaseWrench::from_hand_force(&e.hand_position_m, &f).planar();
            assert!((e.planar.tau_z_nm - truth.tau_z_nm).abs() < tolerance * truth.tau_z_nm.abs());
        }
    }

    #[test]
    fn tilting_the_arm_fades_the_planar_command() {
        // Section VI: the same horizontal pull, arm tilted up or down from level.
        let ups: Vec<f64> = (0..=10).map(|i| HOME[1] + 0.145 * f64::from(i)).collect();
        let downs: Vec<f64> = (0..=10).map(|i| HOME[1] - 0.095 * f64::from(i)).collect();
        for mode in MODES {
            for sweep in [&ups, &downs] {
                let mut est = irl1(true);
                est.set_mode(mode);
                let mut previous = f64::INFINITY;
                let mut first = None;
                for &tilt in sweep {
                    let (q, _) = settle(&est, tilt, pull(Vector3::new(5.0, 0.0, 0.0)));
                    let e = est.estimate(&q).unwrap();
                    let planar = e.planar.force_n();
                    assert!(planar.is_finite());
                    assert!(
                        planar <= previous + 1e-12,
                        "{mode:?} tilt {tilt}: {planar} > {previous}"
                    );
                    previous = planar;
                    first.get_or_insert(planar);
                }
                let first = first.unwrap_or(0.0);
                let last_tilt = sweep[sweep.len() - 1];
                eprintln!(
                    "{mode:?} tilt {last_tilt:+.2}: planar force {:.3} of level",
                    previous / first
                );
                // Up to 1.0 rad (hand 1.45 rad up) it fades below 5 % (exact modes: cos² e,
                // 1.5 %; paper mode's f_S fades only as cos e); down to the joint limit −1.4
                // (hand 0.95 rad down) to about a third.
                let bound = if last_tilt > 0.0 { 0.05 } else { 0.40 };
                assert!(previous < bound * first, "{mode:?}: {previous} vs {first}");
            }
        }
    }

    #[test]
    fn arm_tilted_to_plus_minus_1_2_rad_commands_less_than_level() {
        // q2 = +1.2 puts the hand slightly past vertical (1.65 rad up), q2 = −1.2 0.75 rad down.
        for mode in MODES {
            let mut est = irl1(true);
            est.set_mode(mode);
            let planar = |est: &Estimator, tilt| {
                let (q, _) = settle(est, tilt, pull(Vector3::new(5.0, 0.0, 0.0)));
                est.estimate(&q).unwrap().planar.force_n()
            };
            let level = planar(&est, HOME[1]);
            let up = planar(&est, 1.2);
            let down = planar(&est, -1.2);
            eprintln!(
                "{mode:?}: q2 = +1.2 → {:.3}, q2 = −1.2 → {:.3} of level",
                up / level,
                down / level
            );
            assert!(
                up < 0.05 * level && down < 0.75 * level,
                "{mode:?}: {up} {down} {level}"
            );
        }
    }

    #[test]
    fn singular_poses_are_flagged_never_nan() {
        // Straight elbow: no axial sensitivity.
        let mut est = irl1(true);
        for mode in [EstimatorMode::ExactAxial, EstimatorMode::ExactLeastSquares] {
            est.set_mode(mode);
            let e = est.estimate(&[0.05, 0.0, 0.0, 0.0]).unwrap();
            assert!(!e.is_valid(), "{mode:?}");
            assert!(matches!(
                e.invalid_reason(),
                Some(
                    InvalidReason::ElbowMomentArmTooSmall { .. }
                        | InvalidReason::IllConditioned { .. }
                )
            ));
            assert_eq!(e.hand_force_n, Vector3::zeros());
            assert_eq!(e.planar, PlanarWrench::ZERO);
        }
        // Hand straight above the tilt joint: the pan cannot tell a side force.
        est.set_mode(EstimatorMode::Paper);
        let up = FRAC_PI_2 - 0.45;
        let e = est.estimate(&[0.1, up, 0.0, 0.9]).unwrap();
        assert!(matches!(
            e.invalid_reason(),
            Some(InvalidReason::PanMomentArmTooSmall { moment_arm_m }) if moment_arm_m.abs() < 1e-9
        ));
        // ... but the pan torque and tilt still reach guidance (on-the-spot rotation).
        let input = e.guidance_input();
        assert!(input.valid && input.wrench == PlanarWrench::ZERO);
        assert!((input.pan_torque_nm - 1.0).abs() < 1e-12);
        assert_eq!(input.shoulder_tilt_rad, up);
    }

    #[test]
    fn non_finite_or_missized_inputs_are_errors() {
        let est = irl1(false);
        let err = est.estimate(&[f64::NAN, 0.0, 0.0, 0.9]).unwrap_err();
        assert!(matches!(
            err,
            EstimatorError::Kinematics(KinematicsError::NonFinite { index: 0, .. })
        ));
        assert!(matches!(
            est.estimate(&[0.0; 3]),
            Err(EstimatorError::Kinematics(
                KinematicsError::WrongLength { .. }
            ))
        ));
        let mut est = est;
        assert!(est.set_k_a(-1.0).is_err());
        assert!(est.set_k_a(f64::INFINITY).is_err());
        assert!(est.set_stiffness(1, 5.0).is_err(), "tilt stays free");
        assert!(est.set_stiffness(0, 0.0).is_err());
        assert!(est.set_reference_rad(&[0.0, 0.0, f64::NAN, 0.9]).is_err());
        assert!(
            est.set_thresholds(EstimatorThresholds {
                min_moment_arm_m: 0.05,
                damping_onset_m: 0.01
            })
            .is_err()
        );
        assert_eq!(est.k_a(), 150.0);
    }

    #[test]
    fn reference_arm_length_is_the_published_045_m() {
        let est = irl1(true);
        assert!((est.reference_arm_length_m() - 0.450).abs() < 1e-3);
    }

    #[test]
    fn mode_switch_takes_effect_at_run_time() {
        let mut est = irl1(true);
        let q = [0.0, -0.45, 0.0, 0.88];
        let paper = est.estimate(&q).unwrap();
        est.set_mode(EstimatorMode::ExactAxial);
        let exact = est.estimate(&q).unwrap();
        assert_eq!(exact.mode, EstimatorMode::ExactAxial);
        // Elbow extended by 0.02 rad: a pull; paper mode reads about a third of it.
        assert!(paper.axial_force_n.x > 0.0 && exact.axial_force_n.x > 0.0);
        let ratio = paper.axial_force_n.norm() / exact.axial_force_n.norm();
        assert!((0.3..0.4).contains(&ratio), "{ratio}");
    }

    proptest! {
        #[test]
        fn any_finite_pose_gives_finite_outputs(
            q in prop::array::uniform4(-4.0f64..4.0),
            mode in prop::sample::select(MODES.to_vec()),
            left in any::<bool>(),
        ) {
            let mut est = irl1(left);
            est.set_mode(mode);
            let e = est.estimate(&q).unwrap();
            let scalars = [e.arm_length_m, e.hand_elevation_rad, e.pan_torque_nm,
                e.conditioning.pan_moment_arm_m, e.conditioning.elbow_moment_arm_m];
            let all = e.hand_force_n.iter()
                .chain(e.axial_force_n.iter())
                .chain(e.side_force_n.iter())
                .chain(e.base_wrench.torque_nm.iter())
                .chain(scalars.iter());
            for v in all {
                prop_assert!(v.is_finite());
            }
            prop_assert!(e.planar.is_finite());
            if !e.is_valid() {
                prop_assert_eq!(e.hand_force_n, Vector3::zeros());
            }
        }

        #[test]
        fn three_dof_recovers_random_forces(
            q in (-1.2f64..1.2, -1.4f64..1.4, 0.3f64..2.5),
            ab in (-40.0f64..40.0, -40.0f64..40.0),
        ) {
            // f = a r̂_2H + b Z3 exactly as the brief's admissible set.
            let mut est = three_dof();
            est.set_mode(EstimatorMode::ExactAxial);
            let q = [q.0, q.1, q.2];
            let poses = est.model().forward(&q).unwrap();
            let r = poses.hand_position_m() - poses.joint_origin_m(1);
            let f = r.normalize() * ab.0 + poses.joint_axis(2).into_inner() * ab.1;
            prop_assume!(f.norm() > 1.0);
            est.set_reference_rad(&equilibrium_reference(&est, &q, &f)).unwrap();
            let e = est.estimate(&q).unwrap();
            prop_assume!(e.is_valid());
            prop_assert!(relative_error(&e.hand_force_n, &f) < 1e-6);
        }
    }
}

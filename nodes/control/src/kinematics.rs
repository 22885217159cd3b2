//! Forward kinematics and geometric Jacobians of one compliant arm, from its modified
//! Denavit-Hartenberg table (Craig; paper Table I).
//!
//! # Convention
//!
//! Frame `i` (the frame of joint `i`, attached to the link that joint `i` moves) is reached
//! from frame `i-1` by
//!
//! ```text
//! T_{i-1,i} = Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i) Tz(d_i),   theta_i = q_i + theta_offset_i
//!
//!           [ cos th          -sin th          0        a      ]
//!         = [ sin th cos al    cos th cos al  -sin al  -sin al d ]
//!           [ sin th sin al    cos th sin al   cos al   cos al d ]
//! ```
//!
//! Joint `i` rotates about its own `Z_i` through the origin `o_i` of frame `i`. Frame 0 of
//! the arm is fixed in the base frame `{B}` by the description's `base_from_arm0` mount, and
//! the hand point `{H}` follows the last joint frame through the tool's fixed row
//! `Rx(alpha) Tx(a) Tz(d)` (no joint variable). Every pose here is expressed in `{B}`.
//!
//! Joints are indexed from 0 in code; the paper numbers them from 1. For IRL-1 (see
//! `deploy/robots/irl1.toml`), index 0 is the shoulder pan, 1 the free shoulder tilt, 2 the
//! shoulder roll and 3 the elbow.
//!
//! # Jacobian
//!
//! For a point `p` carried by link `k`, the geometric Jacobian has, for every joint `j <= k`,
//! the linear column `Z_j × (p − o_j)` and the angular column `Z_j`; joints after `k` do not
//! move the link, so their columns are zero. The transpose maps a force `f` applied at `p` to
//! the joint torques it produces, `τ = J_vᵀ f` (virtual work), which is how the estimator and
//! the gravity model use it.
//!
//! The per-cycle functions ([`ArmModel::forward`], [`ArmModel::linear_column`]) work on
//! fixed-size storage and never allocate; [`ArmModel::point_jacobian`] returns a dynamically
//! sized matrix for tools, tests and the simulator.

use handguide_protocol::robot::{ArmDescription, DhRow, JointDescription, JointRole, Mount};
use nalgebra::{Isometry3, Matrix3xX, Translation3, Unit, UnitQuaternion, Vector3};

/// The most joints an arm may have (the description validator allows 1 to 7).
pub const MAX_DOF: usize = 7;

/// Why a kinematic computation was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    /// The joint vector does not have one entry per joint.
    #[error("expected {expected} joint values, got {got}")]
    WrongLength {
        /// The arm's number of joints.
        expected: usize,
        /// The length that was passed.
        got: usize,
    },
    /// A joint value is NaN or infinite.
    #[error("joint {index} `{name}`: value is not finite ({value})")]
    NonFinite {
        /// Index of the joint (0 = first joint from the shoulder).
        index: usize,
        /// The joint's name from the description.
        name: String,
        /// The offending value.
        value: f64,
    },
    /// A link index past the last joint.
    #[error("link {link} does not exist: the arm has {dof} links")]
    NoSuchLink {
        /// The requested link.
        link: usize,
        /// The arm's number of joints (and moving links).
        dof: usize,
    },
    /// The description cannot be turned into a model.
    #[error("invalid arm model: {0}")]
    InvalidModel(String),
}

/// The kinematic and inertial model of one arm, built once from its [`ArmDescription`].
///
/// ```
/// use handguide_control::kinematics::ArmModel;
/// use handguide_protocol::robot::RobotDescription;
///
/// let robot = RobotDescription::irl1();
/// let arm = ArmModel::new(&robot.arms.left, robot.gravity_mps2).unwrap();
/// assert_eq!(arm.dof(), 4);
/// // Home pose: upper arm 0.45 rad down, elbow bent 0.9 rad up: gripper level with the shoulder.
/// let poses = arm.forward(&[0.0, -0.45, 0.0, 0.9]).unwrap();
/// let shoulder = poses.joint_origin_m(1);
/// let hand = poses.hand_position_m();
/// assert!((hand.z - shoulder.z).abs() < 1e-12);
/// assert!(((hand - shoulder).norm() - 0.450).abs() < 1e-3);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct ArmModel {
    joints: Vec<JointDescription>,
    /// Each joint's [`DhFixed`], in the order of `joints`.
    fixed: Vec<DhFixed>,
    base_from_arm0: Isometry3<f64>,
    last_from_hand: Isometry3<f64>,
    gripper_mass_kg: f64,
    gravity_mps2: f64,
}

/// Every frame of the arm at one configuration, in `{B}`. Fixed-size (no allocation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmPoses {
    dof: usize,
    base_from_joint: [Isometry3<f64>; MAX_DOF],
    base_from_hand: Isometry3<f64>,
}

/// The geometric Jacobian of one point: `ṗ = linear q̇`, `ω = angular q̇` (both in `{B}`).
#[derive(Debug, Clone, PartialEq)]
pub struct PointJacobian {
    /// Linear part `J_v` (3 × dof), columns `Z_j × (p − o_j)`; metres per radian.
    pub linear: Matrix3xX<f64>,
    /// Angular part `J_ω` (3 × dof), columns `Z_j`; dimensionless.
    pub angular: Matrix3xX<f64>,
}

/// The transform of one modified DH row at joint angle `theta_rad` (offset already added).
///
/// ```
/// use handguide_control::kinematics::dh_transform;
/// use handguide_protocol::robot::DhRow;
/// use nalgebra::Vector3;
///
/// // alpha = 90°: the new Z axis is the old -Y, and d moves along it.
/// let row = DhRow { alpha_rad: std::f64::consts::FRAC_PI_2, a_m: 0.1, d_m: 0.2, theta_offset_rad: 0.0 };
/// let t = dh_transform(&row, 0.0);
/// assert!((t.translation.vector - Vector3::new(0.1, -0.2, 0.0)).norm() < 1e-12);
/// assert!((t.rotation * Vector3::z() - Vector3::new(0.0, -1.0, 0.0)).norm() < 1e-12);
/// ```
pub fn dh_transform(row: &DhRow, theta_rad: f64) -> Isometry3<f64> {
    DhFixed::of(row).at(theta_rad)
}

/// The part of a DH row's transform that does not depend on the joint angle (the twist
/// `Rx(α)` and the translation), computed once per model: [`ArmModel::forward`] then takes
/// one sine and cosine per joint instead of three, with the same result bit for bit.
#[derive(Debug, Clone, Copy, PartialEq)]
struct DhFixed {
    translation: Translation3<f64>,
    twist: UnitQuaternion<f64>,
}

impl DhFixed {
    fn of(row: &DhRow) -> Self {
        let (sa, ca) = row.alpha_rad.sin_cos();
        DhFixed {
            translation: Translation3::new(row.a_m, -sa * row.d_m, ca * row.d_m),
            twist: UnitQuaternion::from_axis_angle(&Vector3::x_axis(), row.alpha_rad),
        }
    }

    fn at(&self, theta_rad: f64) -> Isometry3<f64> {
        let rotation = self.twist * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta_rad);
        Isometry3::from_parts(self.translation, rotation)
    }
}

/// The transform of a [`Mount`]: translation, then `Rz(yaw) Ry(pitch) Rx(roll)`.
///
/// ```
/// use handguide_control::kinematics::mount_transform;
/// use handguide_protocol::robot::Mount;
/// use nalgebra::Vector3;
///
/// let m = Mount { xyz_m: [1.0, 2.0, 3.0], rpy_rad: [0.0, 0.0, std::f64::consts::FRAC_PI_2] };
/// let t = mount_transform(&m);
/// assert!((t * nalgebra::Point3::new(1.0, 0.0, 0.0) - nalgebra::Point3::new(1.0, 3.0, 3.0)).norm() < 1e-12);
/// ```
pub fn mount_transform(mount: &Mount) -> Isometry3<f64> {
    let [x, y, z] = mount.xyz_m;
    let [roll, pitch, yaw] = mount.rpy_rad;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(roll, pitch, yaw),
    )
}

impl ArmModel {
    /// Builds the model of `arm` under gravity `gravity_mps2` (positive, along −z of `{B}`).
    ///
    /// The description is normally validated by the protocol crate already; this checks
    /// only what the kinematics itself relies on (1 to [`MAX_DOF`] joints, finite numbers).
    ///
    /// ```
    /// use handguide_control::kinematics::{ArmModel, KinematicsError};
    /// use handguide_protocol::robot::RobotDescription;
    ///
    /// let robot = RobotDescription::irl1();
    /// assert!(ArmModel::new(&robot.arms.right, 9.81).is_ok());
    /// let err = ArmModel::new(&robot.arms.right, f64::NAN).unwrap_err();
    /// assert!(matches!(err, KinematicsError::InvalidModel(_)));
    /// ```
    pub fn new(arm: &ArmDescription, gravity_mps2: f64) -> Result<Self, KinematicsError> {
        let dof = arm.joints.len();
        if dof == 0 || dof > MAX_DOF {
            return Err(KinematicsError::InvalidModel(format!(
                "an arm needs 1 to {MAX_DOF} joints, this one has {dof}"
            )));
        }
        if !(gravity_mps2.is_finite() && gravity_mps2 >= 0.0) {
            return Err(KinematicsError::InvalidModel(format!(
                "gravity must be finite and >= 0, is {gravity_mps2}"
            )));
        }
        for (i, j) in arm.joints.iter().enumerate() {
            let numbers = [
                j.dh.alpha_rad,
                j.dh.a_m,
                j.dh.d_m,
                j.dh.theta_offset_rad,
                j.link.mass_kg,
                j.link.com_m[0],
                j.link.com_m[1],
                j.link.com_m[2],
            ];
            if numbers.iter().any(|v| !v.is_finite()) {
                return Err(KinematicsError::InvalidModel(format!(
                    "joint {i} `{}` has a non-finite DH or mass parameter",
                    j.name
                )));
            }
        }
        let tool = &arm.tool;
        if ![tool.alpha_rad, tool.a_m, tool.d_m, tool.gripper_mass_kg]
            .iter()
            .all(|v| v.is_finite())
        {
            return Err(KinematicsError::InvalidModel(
                "the tool has a non-finite parameter".into(),
            ));
        }
        let base_from_arm0 = mount_transform(&arm.base_from_arm0);
        if !base_from_arm0
            .translation
            .vector
            .iter()
            .all(|v| v.is_finite())
        {
            return Err(KinematicsError::InvalidModel(
                "base_from_arm0 is not finite".into(),
            ));
        }
        let tool_row = DhRow {
            alpha_rad: tool.alpha_rad,
            a_m: tool.a_m,
            d_m: tool.d_m,
            theta_offset_rad: 0.0,
        };
        Ok(Self {
            joints: arm.joints.clone(),
            fixed: arm.joints.iter().map(|j| DhFixed::of(&j.dh)).collect(),
            base_from_arm0,
            last_from_hand: dh_transform(&tool_row, 0.0),
            gripper_mass_kg: tool.gripper_mass_kg,
            gravity_mps2,
        })
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.joints.len()
    }

    /// The joints, from the shoulder outward, as described.
    pub fn joints(&self) -> &[JointDescription] {
        &self.joints
    }

    /// Index of the first joint with `role`, if any.
    pub fn joint_index(&self, role: JointRole) -> Option<usize> {
        self.joints.iter().position(|j| j.role == role)
    }

    /// Gravity acceleration (positive, acting along −z of `{B}`).
    pub fn gravity_mps2(&self) -> f64 {
        self.gravity_mps2
    }

    /// Mass of the gripper, a point mass at `{H}`.
    pub fn gripper_mass_kg(&self) -> f64 {
        self.gripper_mass_kg
    }

    /// Pose of the arm's frame 0 in `{B}`.
    pub fn base_from_arm0(&self) -> &Isometry3<f64> {
        &self.base_from_arm0
    }

    /// Fixed transform from the last joint frame to the hand point `{H}`.
    pub fn last_from_hand(&self) -> &Isometry3<f64> {
        &self.last_from_hand
    }

    /// Checks that `values` has one finite entry per joint.
    ///
    /// ```
    /// use handguide_control::kinematics::{ArmModel, KinematicsError};
    /// use handguide_protocol::robot::RobotDescription;
    ///
    /// let robot = RobotDescription::irl1();
    /// let arm = ArmModel::new(&robot.arms.left, 9.81).unwrap();
    /// let err = arm.check_joint_values(&[0.0, f64::NAN, 0.0, 0.0]).unwrap_err();
    /// assert_eq!(err.to_string(), "joint 1 `shoulder_tilt`: value is not finite (NaN)");
    /// assert!(matches!(arm.check_joint_values(&[0.0]), Err(KinematicsError::WrongLength { expected: 4, got: 1 })));
    /// ```
    pub fn check_joint_values(&self, values: &[f64]) -> Result<(), KinematicsError> {
        if values.len() != self.dof() {
            return Err(KinematicsError::WrongLength {
                expected: self.dof(),
                got: values.len(),
            });
        }
        match values.iter().position(|v| !v.is_finite()) {
            Some(index) => Err(KinematicsError::NonFinite {
                index,
                name: self.joints[index].name.clone(),
                value: values[index],
            }),
            None => Ok(()),
        }
    }

    /// Forward kinematics: the pose in `{B}` of every joint frame and of the hand, at joint
    /// positions `q_rad` (one per joint, the joint coordinates before the DH offsets).
    ///
    /// `base_from_joint(i) = base_from_arm0 · T_{0,1}(q_0) ⋯ T_{i-1,i}(q_i)`,
    /// `base_from_hand = base_from_joint(dof−1) · last_from_hand`.
    ///
    /// ```
    /// use handguide_control::kinematics::ArmModel;
    /// use handguide_protocol::robot::RobotDescription;
    /// use nalgebra::Vector3;
    ///
    /// let robot = RobotDescription::irl1();
    /// let arm = ArmModel::new(&robot.arms.left, 9.81).unwrap();
    /// // q = 0: upper arm and forearm straight forward, horizontal, 5 cm outboard of the pan axis.
    /// let p = arm.forward(&[0.0; 4]).unwrap();
    /// assert!((p.hand_position_m() - Vector3::new(0.05 + 0.50, 0.22 + 0.05, 1.05)).norm() < 1e-12);
    /// assert!((p.joint_axis(0).into_inner() - Vector3::z()).norm() < 1e-12);
    /// assert!((p.joint_axis(1).into_inner() + Vector3::y()).norm() < 1e-12);
    /// ```
    pub fn forward(&self, q_rad: &[f64]) -> Result<ArmPoses, KinematicsError> {
        self.check_joint_values(q_rad)?;
        let mut base_from_joint = [Isometry3::identity(); MAX_DOF];
        let mut current = self.base_from_arm0;
        for (i, ((joint, fixed), q)) in self.joints.iter().zip(&self.fixed).zip(q_rad).enumerate() {
            current *= fixed.at(q + joint.dh.theta_offset_rad);
            base_from_joint[i] = current;
        }
        Ok(ArmPoses {
            dof: self.dof(),
            base_from_joint,
            base_from_hand: current * self.last_from_hand,
        })
    }

    /// Linear Jacobian column of joint `joint` for a point at `point_m` (in `{B}`) carried by
    /// a link at or after `joint`: `Z_j × (p − o_j)`. Allocation-free building block.
    ///
    /// ```
    /// use handguide_control::kinematics::ArmModel;
    /// use handguide_protocol::robot::RobotDescription;
    ///
    /// let robot = RobotDescription::irl1();
    /// let arm = ArmModel::new(&robot.arms.left, 9.81).unwrap();
    /// let p = arm.forward(&[0.0; 4]).unwrap();
    /// // Panning moves the straight, forward arm's hand sideways (+y) at its 0.50 m lever arm.
    /// let c = ArmModel::linear_column(&p, 0, &p.hand_position_m());
    /// assert!((c.y - 0.50).abs() < 1e-12 && c.x.abs() < 0.06);
    /// ```
    pub fn linear_column(poses: &ArmPoses, joint: usize, point_m: &Vector3<f64>) -> Vector3<f64> {
        poses
            .joint_axis(joint)
            .cross(&(point_m - poses.joint_origin_m(joint)))
    }

    /// Geometric Jacobian of a point at `point_m` (in `{B}`) rigidly attached to link `link`
    /// (the link joint `link` moves). Columns of joints after `link` are zero.
    ///
    /// ```
    /// use handguide_control::kinematics::ArmModel;
    /// use handguide_protocol::robot::RobotDescription;
    ///
    /// let robot = RobotDescription::irl1();
    /// let arm = ArmModel::new(&robot.arms.left, 9.81).unwrap();
    /// let p = arm.forward(&[0.0, 0.0, 0.0, 0.9]).unwrap();
    /// let elbow = p.joint_origin_m(3);
    /// let j = arm.point_jacobian(&p, 2, &elbow).unwrap();
    /// // The elbow point sits on the roll and elbow axes: only pan and tilt move it.
    /// assert!(j.linear.column(2).norm() < 1e-12 && j.linear.column(3).norm() < 1e-12);
    /// assert!(j.linear.column(1).norm() > 0.2);
    /// ```
    pub fn point_jacobian(
        &self,
        poses: &ArmPoses,
        link: usize,
        point_m: &Vector3<f64>,
    ) -> Result<PointJacobian, KinematicsError> {
        if link >= self.dof() || poses.dof() != self.dof() {
            return Err(KinematicsError::NoSuchLink {
                link,
                dof: self.dof(),
            });
        }
        let mut linear = Matrix3xX::zeros(self.dof());
        let mut angular = Matrix3xX::zeros(self.dof());
        for j in 0..=link {
            linear.set_column(j, &Self::linear_column(poses, j, point_m));
            angular.set_column(j, &poses.joint_axis(j).into_inner());
        }
        Ok(PointJacobian { linear, angular })
    }

    /// Geometric Jacobian of the hand point `{H}` (on the last link).
    ///
    /// ```
    /// use handguide_control::kinematics::ArmModel;
    /// use handguide_protocol::robot::RobotDescription;
    ///
    /// let robot = RobotDescription::irl1();
    /// let arm = ArmModel::new(&robot.arms.left, 9.81).unwrap();
    /// let p = arm.forward(&[0.0; 4]).unwrap();
    /// let j = arm.hand_jacobian(&p);
    /// // Straight arm: the elbow cannot move the hand along the arm (the paper's singularity).
    /// assert!(j.linear.column(3).x.abs() < 1e-12);
    /// ```
    pub fn hand_jacobian(&self, poses: &ArmPoses) -> PointJacobian {
        let last = self.dof() - 1;
        let hand = poses.hand_position_m();
        let mut linear = Matrix3xX::zeros(self.dof());
        let mut angular = Matrix3xX::zeros(self.dof());
        for j in 0..=last {
            linear.set_column(j, &Self::linear_column(poses, j, &hand));
            angular.set_column(j, &poses.joint_axis(j).into_inner());
        }
        PointJacobian { linear, angular }
    }
}

impl ArmPoses {
    /// Number of joint frames.
    pub fn dof(&self) -> usize {
        self.dof
    }

    /// Pose of every joint frame in `{B}`, from the shoulder outward (`dof` entries).
    pub fn base_from_joint(&self) -> &[Isometry3<f64>] {
        &self.base_from_joint[..self.dof]
    }

    /// Pose of the hand frame `{H}` in `{B}`.
    pub fn base_from_hand(&self) -> &Isometry3<f64> {
        &self.base_from_hand
    }

    /// Origin `o_i` of joint frame `i` in `{B}` (a point on joint `i`'s axis).
    ///
    /// # Panics
    /// If `i >= dof()`.
    pub fn joint_origin_m(&self, i: usize) -> Vector3<f64> {
        self.base_from_joint()[i].translation.vector
    }

    /// Unit rotation axis `Z_i` of joint `i` in `{B}`.
    ///
    /// # Panics
    /// If `i >= dof()`.
    pub fn joint_axis(&self, i: usize) -> Unit<Vector3<f64>> {
        Unit::new_unchecked(self.base_from_joint()[i].rotation * Vector3::z())
    }

    /// Position of the hand point `{H}` in `{B}` (`r_BH`).
    pub fn hand_position_m(&self) -> Vector3<f64> {
        self.base_from_hand.translation.vector
    }

    /// Where a point fixed in joint frame `i` (coordinates `point_in_joint_m`) is in `{B}`.
    ///
    /// # Panics
    /// If `i >= dof()`.
    pub fn point_in_base_m(&self, i: usize, point_in_joint_m: &Vector3<f64>) -> Vector3<f64> {
        self.base_from_joint()[i].transform_vector(point_in_joint_m) + self.joint_origin_m(i)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use handguide_protocol::robot::RobotDescription;
    use proptest::prelude::*;

    fn irl1_left() -> ArmModel {
        let robot = RobotDescription::irl1();
        ArmModel::new(&robot.arms.left, robot.gravity_mps2).unwrap()
    }

    fn irl1_right() -> ArmModel {
        let robot = RobotDescription::irl1();
        ArmModel::new(&robot.arms.right, robot.gravity_mps2).unwrap()
    }

    fn close(a: &Vector3<f64>, b: &Vector3<f64>, tol: f64) -> bool {
        (a - b).norm() < tol
    }

    /// Hand computation from the DH comments of `irl1.toml`, for the left arm whose pan axis
    /// sits at (0.05, 0.22, 1.05) and tilt joint 5 cm further out (+y):
    /// - q = 0: upper arm forward (elbow at x + 0.25), forearm straight (hand at x + 0.50).
    /// - home q = [0, −0.45, 0, 0.9]: upper arm 0.45 rad below horizontal, forearm 0.45 rad
    ///   above: the hand is level with the shoulder, 2 · 0.25 cos 0.45 ahead of it.
    /// - pan +90°: the whole arm swings to +y about the pan axis.
    /// - roll +90° with the elbow at +90°: with roll at 0 the elbow bends the forearm up; a
    ///   +90° roll about the forward upper arm turns "up" into −y (inward for the left arm).
    #[test]
    fn forward_kinematics_matches_hand_computation() {
        let arm = irl1_left();
        let tilt_origin = Vector3::new(0.05, 0.27, 1.05);

        let p = arm.forward(&[0.0; 4]).unwrap();
        assert!(close(
            &p.joint_origin_m(0),
            &Vector3::new(0.05, 0.22, 1.05),
            1e-12
        ));
        assert!(close(&p.joint_origin_m(1), &tilt_origin, 1e-12));
        assert!(close(
            &p.joint_origin_m(2),
            &Vector3::new(0.30, 0.27, 1.05),
            1e-12
        ));
        assert!(close(
            &p.joint_origin_m(3),
            &Vector3::new(0.30, 0.27, 1.05),
            1e-12
        ));
        assert!(close(
            &p.hand_position_m(),
            &Vector3::new(0.55, 0.27, 1.05),
            1e-12
        ));
        assert!(close(&p.joint_axis(0), &Vector3::z(), 1e-12));
        assert!(close(&p.joint_axis(1), &-Vector3::y(), 1e-12));
        assert!(close(&p.joint_axis(2), &Vector3::x(), 1e-12));
        assert!(close(&p.joint_axis(3), &-Vector3::y(), 1e-12));

        let (s, c) = 0.45_f64.sin_cos();
        let p = arm.forward(&[0.0, -0.45, 0.0, 0.9]).unwrap();
        let elbow = tilt_origin + Vector3::new(0.25 * c, 0.0, -0.25 * s);
        assert!(close(&p.joint_origin_m(3), &elbow, 1e-12));
        assert!(close(
            &p.hand_position_m(),
            &(tilt_origin + Vector3::new(0.5 * c, 0.0, 0.0)),
            1e-12
        ));

        let p = arm
            .forward(&[std::f64::consts::FRAC_PI_2, 0.0, 0.0, 0.0])
            .unwrap();
        assert!(close(
            &p.hand_position_m(),
            &Vector3::new(0.0, 0.72, 1.05),
            1e-12
        ));

        let h = std::f64::consts::FRAC_PI_2;
        let p = arm.forward(&[0.0, 0.0, h, h]).unwrap();
        assert!(close(
            &p.hand_position_m(),
            &Vector3::new(0.30, 0.02, 1.05),
            1e-12
        ));

        // Tilt +0.5 raises the straight arm.
        let p = arm.forward(&[0.0, 0.5, 0.0, 0.0]).unwrap();
        let dir = (p.hand_position_m() - tilt_origin) / 0.5;
        assert!(close(
            &dir,
            &Vector3::new(0.5_f64.cos(), 0.0, 0.5_f64.sin()),
            1e-12
        ));
    }

    #[test]
    fn right_arm_mirrors_left_positions() {
        let (l, r) = (irl1_left(), irl1_right());
        let q = [0.0, -0.45, 0.0, 0.9];
        let pl = l.forward(&q).unwrap().hand_position_m();
        let pr = r.forward(&q).unwrap().hand_position_m();
        assert!(close(&pl, &Vector3::new(pr.x, -pr.y, pr.z), 1e-12));
    }

    #[test]
    fn bad_joint_vectors_are_refused_with_the_joint_named() {
        let arm = irl1_left();
        assert_eq!(
            arm.forward(&[0.0; 3]).unwrap_err(),
            KinematicsError::WrongLength {
                expected: 4,
                got: 3
            }
        );
        let err = arm.forward(&[0.0, 0.0, 0.0, f64::INFINITY]).unwrap_err();
        assert!(
            matches!(&err, KinematicsError::NonFinite { index: 3, name, .. } if name == "elbow")
        );
        let p = arm.forward(&[0.0; 4]).unwrap();
        assert!(matches!(
            arm.point_jacobian(&p, 4, &Vector3::zeros()),
            Err(KinematicsError::NoSuchLink { link: 4, dof: 4 })
        ));
    }

    /// Angular velocity from two nearby orientations: `R(q+h) R(q)ᵀ ≈ I + h [ω]×`.
    fn angular_difference(a: &Isometry3<f64>, b: &Isometry3<f64>) -> Vector3<f64> {
        (b.rotation * a.rotation.inverse()).scaled_axis()
    }

    /// Central-difference Jacobian of a point fixed in link `link`, compared column by column
    /// with the geometric Jacobian.
    fn check_against_finite_differences(
        arm: &ArmModel,
        q: &[f64],
        link: usize,
        local: Vector3<f64>,
    ) {
        let h = 1e-6;
        let poses = arm.forward(q).unwrap();
        let point = poses.point_in_base_m(link, &local);
        let jac = arm.point_jacobian(&poses, link, &point).unwrap();
        for j in 0..arm.dof() {
            let mut qp = q.to_vec();
            let mut qm = q.to_vec();
            qp[j] += h;
            qm[j] -= h;
            let pp = arm.forward(&qp).unwrap();
            let pm = arm.forward(&qm).unwrap();
            let dv =
                (pp.point_in_base_m(link, &local) - pm.point_in_base_m(link, &local)) / (2.0 * h);
            let dw = angular_difference(&pm.base_from_joint()[link], &pp.base_from_joint()[link])
                / (2.0 * h);
            assert!(
                (jac.linear.column(j) - dv).norm() < 1e-8,
                "linear column {j} at {q:?}: {} vs {dv}",
                jac.linear.column(j)
            );
            assert!(
                (jac.angular.column(j) - dw).norm() < 1e-8,
                "angular column {j}"
            );
        }
        let hand = arm.hand_jacobian(&poses);
        let last = arm.dof() - 1;
        let again = arm
            .point_jacobian(&poses, last, &poses.hand_position_m())
            .unwrap();
        assert_eq!(hand, again);
    }

    proptest! {
        #[test]
        fn jacobian_matches_finite_differences_of_fk(
            q in prop::array::uniform4(-1.5f64..1.5),
            link in 0usize..4,
            local in prop::array::uniform3(-0.3f64..0.3),
        ) {
            check_against_finite_differences(&irl1_left(), &q, link, Vector3::from(local));
            check_against_finite_differences(&irl1_right(), &q, link, Vector3::from(local));
        }

        #[test]
        fn hand_jacobian_matches_finite_differences(q in prop::array::uniform4(-2.0f64..2.0)) {
            let arm = irl1_left();
            let poses = arm.forward(&q).unwrap();
            let jac = arm.hand_jacobian(&poses);
            let h = 1e-6;
            for j in 0..4 {
                let mut qp = q;
                let mut qm = q;
                qp[j] += h;
                qm[j] -= h;
                let dv = (arm.forward(&qp).unwrap().hand_position_m()
                    - arm.forward(&qm).unwrap().hand_position_m()) / (2.0 * h);
                prop_assert!((jac.linear.column(j) - dv).norm() < 1e-8);
            }
        }

        #[test]
        fn axes_stay_unit_and_finite(q in prop::array::uniform4(-10.0f64..10.0)) {
            let p = irl1_left().forward(&q).unwrap();
            for i in 0..4 {
                prop_assert!((p.joint_axis(i).norm() - 1.0).abs() < 1e-12);
            }
            prop_assert!(p.hand_position_m().iter().all(|v| v.is_finite()));
        }
    }
}

//! Gravity torques of an arm from its link masses, by the Jacobian transpose of the weights.
//!
//! Link `i` (the link joint `i` moves) has mass `m_i` with its centre of mass `c_i` fixed in
//! joint frame `i`; the gripper is a point mass `m_H` at `{H}`. Gravity pulls each with
//! `−m g ẑ_B`. The joint torque that *holds the arm still* against gravity is
//!
//! ```text
//! g(q) = Σ_i J_v(c_i)ᵀ m_i g ẑ_B  +  J_v(H)ᵀ m_H g ẑ_B   =   ∂V/∂q,
//! V(q) = Σ_i m_i g z(c_i) + m_H g z(H),
//! ```
//!
//! with `J_v(p)` the linear Jacobian of point `p` on its link
//! ([`crate::kinematics::ArmModel::linear_column`]). The impedance law adds `g(q)` to the
//! spring torque (paper Fig. 1: "all joints are controlled to statically compensate
//! gravity"). This path is Jacobian-based on purpose: the simulator's Newton-Euler plant
//! dynamics compute the same torques another way, so each checks the other. The tests here
//! check it against a finite-difference gradient of the potential energy `V`.

use crate::kinematics::{ArmModel, ArmPoses, KinematicsError};
use nalgebra::{DVector, Vector3};

/// Centre of mass of link `link` in `{B}`.
///
/// # Panics
/// If `link >= model.dof()` or the poses are of another arm.
pub fn link_com_m(model: &ArmModel, poses: &ArmPoses, link: usize) -> Vector3<f64> {
    let com = Vector3::from(model.joints()[link].link.com_m);
    poses.point_in_base_m(link, &com)
}

/// Gravitational potential energy `V = Σ m_i g z(c_i) + m_H g z(H)` (joules, zero at the
/// floor level of `{B}`). Used by the simulator's energy checks and by the tests.
///
/// ```
/// use handguide_control::{dynamics, kinematics::ArmModel};
/// use handguide_protocol::robot::RobotDescription;
///
/// let robot = RobotDescription::irl1();
/// let arm = ArmModel::new(&robot.arms.left, robot.gravity_mps2).unwrap();
/// let low = dynamics::potential_energy_j(&arm, &arm.forward(&[0.0, -1.2, 0.0, 0.0]).unwrap());
/// let high = dynamics::potential_energy_j(&arm, &arm.forward(&[0.0, 1.2, 0.0, 0.0]).unwrap());
/// assert!(high > low);
/// ```
pub fn potential_energy_j(model: &ArmModel, poses: &ArmPoses) -> f64 {
    let g = model.gravity_mps2();
    let links: f64 = (0..model.dof())
        .map(|i| model.joints()[i].link.mass_kg * g * link_com_m(model, poses, i).z)
        .sum();
    links + model.gripper_mass_kg() * g * poses.hand_position_m().z
}

/// Gravity-compensation torques `g(q)` (N·m, one per joint) written into `out_nm`; no
/// allocation. `out_nm` must have one entry per joint.
///
/// ```
/// use handguide_control::{dynamics, kinematics::ArmModel};
/// use handguide_protocol::robot::RobotDescription;
///
/// let robot = RobotDescription::irl1();
/// let arm = ArmModel::new(&robot.arms.left, robot.gravity_mps2).unwrap();
/// let poses = arm.forward(&[0.0, 0.0, 0.0, 0.0]).unwrap();
/// let mut tau = [0.0; 4];
/// dynamics::gravity_torques_into(&arm, &poses, &mut tau).unwrap();
/// // The horizontal arm hangs on its tilt joint, which must push it up: tilt torque > 0.
/// assert!(tau[1] > 1.0);
/// // Nothing weighs on the vertical pan axis.
/// assert!(tau[0].abs() < 1e-12);
/// ```
pub fn gravity_torques_into(
    model: &ArmModel,
    poses: &ArmPoses,
    out_nm: &mut [f64],
) -> Result<(), KinematicsError> {
    let dof = model.dof();
    if out_nm.len() != dof || poses.dof() != dof {
        return Err(KinematicsError::WrongLength {
            expected: dof,
            got: out_nm.len().min(poses.dof()),
        });
    }
    out_nm.fill(0.0);
    let up_g = Vector3::z() * model.gravity_mps2();
    for link in 0..dof {
        let weight_n = up_g * model.joints()[link].link.mass_kg;
        add_point_weight(
            poses,
            link,
            &link_com_m(model, poses, link),
            &weight_n,
            out_nm,
        );
    }
    let gripper_n = up_g * model.gripper_mass_kg();
    add_point_weight(poses, dof - 1, &poses.hand_position_m(), &gripper_n, out_nm);
    Ok(())
}

/// `out += J_v(p)ᵀ w` for a point `p` on `link` carrying the (upward, compensating) force `w`.
fn add_point_weight(
    poses: &ArmPoses,
    link: usize,
    point_m: &Vector3<f64>,
    force_n: &Vector3<f64>,
    out_nm: &mut [f64],
) {
    for (j, tau) in out_nm.iter_mut().enumerate().take(link + 1) {
        *tau += ArmModel::linear_column(poses, j, point_m).dot(force_n);
    }
}

/// Gravity-compensation torques `g(q)` at joint positions `q_rad` (allocating convenience
/// over [`gravity_torques_into`]).
///
/// ```
/// use handguide_control::{dynamics, kinematics::ArmModel};
/// use handguide_protocol::robot::RobotDescription;
///
/// let robot = RobotDescription::irl1();
/// let arm = ArmModel::new(&robot.arms.left, robot.gravity_mps2).unwrap();
/// // Arm hanging straight down: no joint carries a gravity moment.
/// let tau = dynamics::gravity_torques(&arm, &[0.0, -std::f64::consts::FRAC_PI_2, 0.0, 0.0]).unwrap();
/// assert!(tau.amax() < 0.02);
/// ```
pub fn gravity_torques(model: &ArmModel, q_rad: &[f64]) -> Result<DVector<f64>, KinematicsError> {
    let poses = model.forward(q_rad)?;
    let mut out = DVector::zeros(model.dof());
    gravity_torques_into(model, &poses, out.as_mut_slice())?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use handguide_protocol::robot::RobotDescription;
    use proptest::prelude::*;

    fn arm(side_left: bool) -> ArmModel {
        let robot = RobotDescription::irl1();
        let d = if side_left {
            &robot.arms.left
        } else {
            &robot.arms.right
        };
        ArmModel::new(d, robot.gravity_mps2).unwrap()
    }

    /// Central-difference gradient of the potential energy: an independent path (FK only).
    fn potential_gradient(model: &ArmModel, q: &[f64]) -> Vec<f64> {
        let h = 1e-6;
        (0..q.len())
            .map(|j| {
                let mut qp = q.to_vec();
                let mut qm = q.to_vec();
                qp[j] += h;
                qm[j] -= h;
                let vp = potential_energy_j(model, &model.forward(&qp).unwrap());
                let vm = potential_energy_j(model, &model.forward(&qm).unwrap());
                (vp - vm) / (2.0 * h)
            })
            .collect()
    }

    proptest! {
        #[test]
        fn gravity_is_the_gradient_of_potential_energy(
            q in prop::array::uniform4(-2.0f64..2.0),
            left in any::<bool>(),
        ) {
            let model = arm(left);
            let tau = gravity_torques(&model, &q).unwrap();
            let grad = potential_gradient(&model, &q);
            for j in 0..4 {
                prop_assert!((tau[j] - grad[j]).abs() < 1e-6, "joint {j}: {} vs {}", tau[j], grad[j]);
            }
        }
    }

    #[test]
    fn horizontal_straight_arm_tilt_torque_by_hand() {
        // q = 0: arm straight forward from the tilt joint; lever arms about the tilt axis:
        // - tilt bracket 0.4 kg, com (0, 0.03, 0) in frame 2 whose Y2 points forward: 0.03 m;
        // - upper arm 1.0 kg, com (0, 0, −0.12) in frame 3, which sits at the elbow with Z3
        //   pointing forward along the arm: 0.25 − 0.12 = 0.13 m;
        // - forearm 0.8 kg, com (0.12, 0, 0) in frame 4, X4 along the forearm: 0.37 m;
        // - gripper 0.4 kg at the hand: 0.50 m.
        // The pan link's com lies on the pan axis, before the tilt joint: no tilt moment.
        let model = arm(true);
        let tau = gravity_torques(&model, &[0.0; 4]).unwrap();
        let g = 9.81;
        let expected = g * (0.4 * 0.03 + 1.0 * 0.13 + 0.8 * 0.37 + 0.4 * 0.50);
        assert!(
            (tau[1] - expected).abs() < 1e-12,
            "{} vs {expected}",
            tau[1]
        );
    }

    #[test]
    fn wrong_output_length_is_refused() {
        let model = arm(true);
        let poses = model.forward(&[0.0; 4]).unwrap();
        let mut out = [0.0; 3];
        assert!(matches!(
            gravity_torques_into(&model, &poses, &mut out),
            Err(KinematicsError::WrongLength { expected: 4, .. })
        ));
    }
}

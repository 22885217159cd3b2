//! The pose a compliant arm settles in under a steady pull at its gripper: ground truth for
//! tests and tools that feed the guide node recorded-looking joint states without a
//! simulator (the same construction as the estimator's own equilibrium tests).
//!
//! Each stiff joint `i` is a spring about its rest angle, so in static equilibrium
//! `k_i (q_i − q_ref,i) = (J_v(q)ᵀ f)_i`; the free tilt joint is held at the angle the person
//! holds the arm at, and only the part of the pull with no moment about the tilt axis loads
//! the springs (the rest just swings the arm). Solved by fixed-point iteration
//! `q ← q_ref + J_v(q)ᵀ f(q) / k`.

use handguide_control::kinematics::ArmModel;
use handguide_protocol::robot::{ArmDescription, JointRole};
use nalgebra::Vector3;

/// Why no equilibrium was found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StaticsError {
    /// The arm description has no tilt joint, or a stiff joint with zero stiffness.
    #[error("arm description unusable: {0}")]
    Arm(String),
    /// The iteration did not converge (force too large for the springs).
    #[error("no equilibrium after {0} iterations")]
    NoConvergence(usize),
}

/// The joint angles of `arm` at rest (its springs' neutral angles) with the tilt at
/// `tilt_rad`, pulled at the gripper by `pull_base_n` (in `{B}`; its admissible part is
/// applied). Returns the angles and the force actually applied.
pub fn pose_under_pull(
    arm: &ArmDescription,
    gravity_mps2: f64,
    tilt_rad: f64,
    pull_base_n: Vector3<f64>,
) -> Result<(Vec<f64>, Vector3<f64>), StaticsError> {
    let model = ArmModel::new(arm, gravity_mps2).map_err(|e| StaticsError::Arm(e.to_string()))?;
    let tilt = model
        .joint_index(JointRole::Tilt)
        .ok_or_else(|| StaticsError::Arm("no tilt joint".into()))?;
    let reference: Vec<f64> = arm.joints.iter().map(|j| j.impedance.neutral_rad).collect();
    let k: Vec<f64> = arm
        .joints
        .iter()
        .map(|j| j.impedance.stiffness_nm_per_rad)
        .collect();
    if k.iter().enumerate().any(|(i, k)| i != tilt && *k <= 0.0) {
        return Err(StaticsError::Arm("a stiff joint has no stiffness".into()));
    }
    let admissible = |q: &[f64]| -> Result<(Vector3<f64>, Vec<f64>), StaticsError> {
        let poses = model
            .forward(q)
            .map_err(|e| StaticsError::Arm(e.to_string()))?;
        let jac = model.hand_jacobian(&poses).linear;
        let c = jac.column(tilt).normalize();
        let f = pull_base_n - c * c.dot(&pull_base_n);
        let tau: Vec<f64> = (jac.transpose() * f).iter().copied().collect();
        Ok((f, tau))
    };
    let mut q = reference.clone();
    q[tilt] = tilt_rad;
    const ITERATIONS: usize = 1000;
    for _ in 0..ITERATIONS {
        let (_, tau) = admissible(&q)?;
        let next: Vec<f64> = (0..q.len())
            .map(|i| {
                if i == tilt {
                    tilt_rad
                } else {
                    reference[i] + tau[i] / k[i]
                }
            })
            .collect();
        let step = next
            .iter()
            .zip(&q)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        q = next;
        if step < 1e-14 {
            let (f, _) = admissible(&q)?;
            return Ok((q, f));
        }
    }
    Err(StaticsError::NoConvergence(ITERATIONS))
}

#[cfg(test)]
mod tests {
    use super::*;
    use handguide_protocol::robot::RobotDescription;

    #[test]
    fn springs_balance_the_pull() {
        let robot = RobotDescription::irl1();
        let arm = &robot.arms.left;
        let (q, f) = pose_under_pull(arm, 9.81, -0.45, Vector3::new(10.0, 0.0, 0.0)).unwrap();
        let model = ArmModel::new(arm, 9.81).unwrap();
        let jac = model.hand_jacobian(&model.forward(&q).unwrap()).linear;
        let tau = jac.transpose() * f;
        for (i, j) in arm.joints.iter().enumerate() {
            let spring = j.impedance.stiffness_nm_per_rad * (q[i] - j.impedance.neutral_rad);
            if j.role == JointRole::Tilt {
                assert!(tau[i].abs() < 1e-9);
            } else {
                assert!((spring - tau[i]).abs() < 1e-9, "joint {i}");
            }
        }
        assert!(f.x > 5.0);
    }
}

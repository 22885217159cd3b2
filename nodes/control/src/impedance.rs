//! Joint-space impedance law with gravity compensation (paper section II, Fig. 1).
//!
//! Every joint `i` of the arm is commanded
//!
//! ```text
//! τ_i = k_i (q_ref,i − q_i) − b_i q̇_i + g_i(q),     then clamped to ±max_torque_nm,
//! ```
//!
//! a torsion spring of stiffness `k_i` about the reference `q_ref,i`, a viscous damper `b_i`,
//! and the gravity torque `g(q)` of [`crate::dynamics`], so that with no external force the
//! arm rests at its reference. A joint with `k_i = 0` (the shoulder tilt) is free: it holds
//! any angle, gravity compensated, and moves with minimal effort. In static equilibrium under
//! an external force `f` at the hand, `k_i (q_i − q_ref,i) = (J_vᵀ f)_i`: the spring
//! deflections measure the external torques, which is what [`crate::estimator`] reads.
//!
//! The controller never emits a non-finite torque: a non-finite or wrongly sized input (or a
//! result that overflows) zeroes every output and returns an [`ImpedanceFault`] naming the
//! joint. Gains and references can be changed at run time (the paper's authors tuned them by
//! hand) and are validated when set.

use crate::dynamics::gravity_torques_into;
use crate::kinematics::{ArmModel, MAX_DOF};

/// Spring and damper gains of one joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointGains {
    /// Spring stiffness `k` (0 = free joint).
    pub stiffness_nm_per_rad: f64,
    /// Viscous damping `b`.
    pub damping_nms_per_rad: f64,
}

/// A gain or reference that was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GainError {
    /// The joint index is past the last joint.
    #[error("joint {joint} does not exist: the arm has {dof} joints")]
    NoSuchJoint {
        /// Requested joint.
        joint: usize,
        /// Number of joints.
        dof: usize,
    },
    /// The value is not finite, negative, or out of the joint's range.
    #[error("joint {joint} `{name}`: {field} = {value} is not allowed ({reason})")]
    Invalid {
        /// Joint index.
        joint: usize,
        /// Joint name.
        name: String,
        /// Which setting (`stiffness_nm_per_rad`, `damping_nms_per_rad`, `reference_rad`).
        field: &'static str,
        /// The refused value.
        value: f64,
        /// Why.
        reason: &'static str,
    },
}

/// Why a control cycle produced zero torque instead of the impedance law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ImpedanceFault {
    /// An input or output slice has the wrong length.
    #[error("{what}: expected {expected} values, got {got}")]
    WrongLength {
        /// `positions`, `velocities` or `torques`.
        what: &'static str,
        /// Number of joints.
        expected: usize,
        /// The length passed.
        got: usize,
    },
    /// A measured position or velocity is NaN or infinite.
    #[error("joint {joint}: measured {what} is not finite")]
    NonFiniteInput {
        /// `position` or `velocity`.
        what: &'static str,
        /// Joint index.
        joint: usize,
    },
    /// The law overflowed (absurd but finite inputs).
    #[error("joint {joint}: the commanded torque is not finite")]
    NonFiniteTorque {
        /// Joint index.
        joint: usize,
    },
}

/// What a successful cycle did besides computing the law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TorqueReport {
    /// Bit `i` set when joint `i`'s torque was clamped to its `max_torque_nm`.
    pub saturated_mask: u8,
}

impl TorqueReport {
    /// Whether joint `joint`'s torque was clamped.
    pub fn is_saturated(&self, joint: usize) -> bool {
        joint < 8 && self.saturated_mask & (1 << joint) != 0
    }
}

/// The per-arm impedance controller. Build it once, call [`ImpedanceController::torques_into`]
/// every cycle (no allocation).
///
/// ```
/// use handguide_control::{impedance::ImpedanceController, kinematics::ArmModel};
/// use handguide_protocol::robot::RobotDescription;
///
/// let robot = RobotDescription::irl1();
/// let mut ctl = ImpedanceController::new(ArmModel::new(&robot.arms.left, robot.gravity_mps2).unwrap());
/// let mut tau = [0.0; 4];
/// // Pan pushed 0.1 rad off its rest angle: the 10 N·m/rad spring pushes back with 1 N·m.
/// ctl.torques_into(&[0.1, -0.45, 0.0, 0.9], &[0.0; 4], &mut tau).unwrap();
/// assert!((tau[0] + 1.0).abs() < 1e-12);
/// // A NaN reading commands zero torque on every joint and reports which joint.
/// assert!(ctl.torques_into(&[0.0, f64::NAN, 0.0, 0.9], &[0.0; 4], &mut tau).is_err());
/// assert_eq!(tau, [0.0; 4]);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct ImpedanceController {
    model: ArmModel,
    gains: [JointGains; MAX_DOF],
    reference_rad: [f64; MAX_DOF],
    gravity_compensation: bool,
}

impl ImpedanceController {
    /// A controller with the gains and rest angles of the description, gravity compensation on.
    pub fn new(model: ArmModel) -> Self {
        let mut gains = [JointGains {
            stiffness_nm_per_rad: 0.0,
            damping_nms_per_rad: 0.0,
        }; MAX_DOF];
        let mut reference_rad = [0.0; MAX_DOF];
        for (i, j) in model.joints().iter().enumerate() {
            gains[i] = JointGains {
                stiffness_nm_per_rad: j.impedance.stiffness_nm_per_rad,
                damping_nms_per_rad: j.impedance.damping_nms_per_rad,
            };
            reference_rad[i] = j.impedance.neutral_rad;
        }
        Self {
            model,
            gains,
            reference_rad,
            gravity_compensation: true,
        }
    }

    /// The arm model.
    pub fn model(&self) -> &ArmModel {
        &self.model
    }

    /// Current gains of every joint.
    pub fn gains(&self) -> &[JointGains] {
        &self.gains[..self.model.dof()]
    }

    /// Current spring references of every joint.
    pub fn reference_rad(&self) -> &[f64] {
        &self.reference_rad[..self.model.dof()]
    }

    /// Whether `g(q)` is added to the command.
    pub fn gravity_compensation(&self) -> bool {
        self.gravity_compensation
    }

    /// Turns gravity compensation on or off (off is for bench tests of a single joint).
    pub fn set_gravity_compensation(&mut self, on: bool) {
        self.gravity_compensation = on;
    }

    fn joint_name(&self, joint: usize) -> String {
        self.model.joints()[joint].name.clone()
    }

    fn check_joint(&self, joint: usize) -> Result<(), GainError> {
        if joint < self.model.dof() {
            Ok(())
        } else {
            Err(GainError::NoSuchJoint {
                joint,
                dof: self.model.dof(),
            })
        }
    }

    /// Sets one joint's gains at run time; both must be finite and non-negative. On error
    /// nothing changes.
    ///
    /// ```
    /// use handguide_control::{impedance::{ImpedanceController, JointGains}, kinematics::ArmModel};
    /// use handguide_protocol::robot::RobotDescription;
    ///
    /// let robot = RobotDescription::irl1();
    /// let mut ctl = ImpedanceController::new(ArmModel::new(&robot.arms.left, 9.81).unwrap());
    /// let soft = JointGains { stiffness_nm_per_rad: 4.0, damping_nms_per_rad: 0.2 };
    /// ctl.set_gains(0, soft).unwrap();
    /// assert_eq!(ctl.gains()[0], soft);
    /// let bad = JointGains { stiffness_nm_per_rad: -1.0, damping_nms_per_rad: 0.2 };
    /// assert!(ctl.set_gains(0, bad).is_err());
    /// assert_eq!(ctl.gains()[0], soft);
    /// ```
    pub fn set_gains(&mut self, joint: usize, gains: JointGains) -> Result<(), GainError> {
        self.check_joint(joint)?;
        for (field, value) in [
            ("stiffness_nm_per_rad", gains.stiffness_nm_per_rad),
            ("damping_nms_per_rad", gains.damping_nms_per_rad),
        ] {
            let reason = if !value.is_finite() {
                "must be finite"
            } else if value < 0.0 {
                "must be >= 0"
            } else {
                continue;
            };
            return Err(GainError::Invalid {
                joint,
                name: self.joint_name(joint),
                field,
                value,
                reason,
            });
        }
        self.gains[joint] = gains;
        Ok(())
    }

    /// Sets one joint's spring reference at run time; it must be finite and within the
    /// joint's limits.
    pub fn set_reference_rad(&mut self, joint: usize, reference_rad: f64) -> Result<(), GainError> {
        self.check_joint(joint)?;
        let limits = self.model.joints()[joint].limits;
        let reason = if !reference_rad.is_finite() {
            "must be finite"
        } else if !(limits.min_rad..=limits.max_rad).contains(&reference_rad) {
            "must lie within the joint limits"
        } else {
            self.reference_rad[joint] = reference_rad;
            return Ok(());
        };
        Err(GainError::Invalid {
            joint,
            name: self.joint_name(joint),
            field: "reference_rad",
            value: reference_rad,
            reason,
        })
    }

    /// One control cycle: the clamped impedance torques for measured positions `q_rad` and
    /// velocities `qd_radps`, written into `out_nm` (one per joint). On error every entry of
    /// `out_nm` is zero.
    pub fn torques_into(
        &self,
        q_rad: &[f64],
        qd_radps: &[f64],
        out_nm: &mut [f64],
    ) -> Result<TorqueReport, ImpedanceFault> {
        let result = self.law(q_rad, qd_radps, out_nm, None);
        if result.is_err() {
            out_nm.fill(0.0);
        }
        result
    }

    /// [`torques_into`](Self::torques_into), and the part of those torques a joint module
    /// closing the spring and damper itself still needs from the host: the gravity
    /// compensation (0 when it is off), clamped to the joint's torque limit, into
    /// `feedforward_nm`. The module adds `k (q_ref − q) − d q̇` at its own rate, from its own
    /// measurements. On error every entry of both is zero.
    pub fn torques_and_feedforward_into(
        &self,
        q_rad: &[f64],
        qd_radps: &[f64],
        out_nm: &mut [f64],
        feedforward_nm: &mut [f64],
    ) -> Result<TorqueReport, ImpedanceFault> {
        let result = self.law(q_rad, qd_radps, out_nm, Some(&mut *feedforward_nm));
        if result.is_err() {
            out_nm.fill(0.0);
            feedforward_nm.fill(0.0);
        }
        result
    }

    fn law(
        &self,
        q_rad: &[f64],
        qd_radps: &[f64],
        out_nm: &mut [f64],
        feedforward_nm: Option<&mut [f64]>,
    ) -> Result<TorqueReport, ImpedanceFault> {
        let dof = self.model.dof();
        for (what, got) in [
            ("positions", q_rad.len()),
            ("velocities", qd_radps.len()),
            ("torques", out_nm.len()),
            (
                "feed-forward torques",
                feedforward_nm.as_ref().map_or(dof, |f| f.len()),
            ),
        ] {
            if got != dof {
                return Err(ImpedanceFault::WrongLength {
                    what,
                    expected: dof,
                    got,
                });
            }
        }
        for (what, values) in [("position", q_rad), ("velocity", qd_radps)] {
            if let Some(joint) = values.iter().position(|v| !v.is_finite()) {
                return Err(ImpedanceFault::NonFiniteInput { what, joint });
            }
        }
        if self.gravity_compensation {
            let poses = self
                .model
                .forward(q_rad)
                .map_err(|_| ImpedanceFault::NonFiniteInput {
                    what: "position",
                    joint: 0,
                })?;
            gravity_torques_into(&self.model, &poses, out_nm).map_err(|_| {
                ImpedanceFault::WrongLength {
                    what: "torques",
                    expected: dof,
                    got: out_nm.len(),
                }
            })?;
        } else {
            out_nm.fill(0.0);
        }
        if let Some(ff) = feedforward_nm {
            for (i, (f, g)) in ff.iter_mut().zip(out_nm.iter()).enumerate() {
                let max = self.model.joints()[i].limits.max_torque_nm;
                *f = g.clamp(-max, max);
            }
        }
        let mut report = TorqueReport::default();
        for (i, tau) in out_nm.iter_mut().enumerate() {
            let g = self.gains[i];
            let raw = *tau + g.stiffness_nm_per_rad * (self.reference_rad[i] - q_rad[i])
                - g.damping_nms_per_rad * qd_radps[i];
            if !raw.is_finite() {
                return Err(ImpedanceFault::NonFiniteTorque { joint: i });
            }
            let max = self.model.joints()[i].limits.max_torque_nm;
            *tau = raw.clamp(-max, max);
            if raw.abs() > max {
                report.saturated_mask |= 1 << i;
            }
        }
        Ok(report)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::potential_energy_j;
    use handguide_protocol::robot::RobotDescription;
    use proptest::prelude::*;

    fn controller() -> ImpedanceController {
        let robot = RobotDescription::irl1();
        ImpedanceController::new(ArmModel::new(&robot.arms.left, robot.gravity_mps2).unwrap())
    }

    /// Gravity's joint torques as the gradient of the arm's potential energy (central
    /// differences of `Σ m g z_com` over the forward kinematics): ground truth independent of
    /// the Jacobian-transpose path the controller uses.
    fn gravity_from_energy(ctl: &ImpedanceController, q: &[f64; 4]) -> [f64; 4] {
        let v = |q: &[f64; 4]| potential_energy_j(ctl.model(), &ctl.model().forward(q).unwrap());
        let h = 1e-6;
        std::array::from_fn(|i| {
            let (mut qp, mut qm) = (*q, *q);
            qp[i] += h;
            qm[i] -= h;
            (v(&qp) - v(&qm)) / (2.0 * h)
        })
    }

    #[test]
    fn at_rest_on_reference_the_command_is_pure_gravity_compensation() {
        let ctl = controller();
        let q = [0.0, -0.45, 0.0, 0.9];
        let mut tau = [0.0; 4];
        ctl.torques_into(&q, &[0.0; 4], &mut tau).unwrap();
        let g = gravity_from_energy(&ctl, &q);
        assert!(g.iter().any(|t| t.abs() > 0.1), "{g:?}");
        for i in 0..4 {
            assert!((tau[i] - g[i]).abs() < 1e-6, "joint {i}: {tau:?} vs {g:?}");
        }
    }

    #[test]
    fn the_feedforward_is_gravity_and_the_module_adds_the_spring_and_damper() {
        // Away from the reference and moving: the feed-forward is gravity (from the energy,
        // not the controller's path), and a module adding `k (q_ref − q) − d q̇` with the
        // description's gains gets the host's whole law back.
        let robot = RobotDescription::irl1();
        let ctl = controller();
        let q = [0.2, -0.7, -0.3, 1.1];
        let qd = [0.4, -0.2, 0.9, -0.5];
        let (mut total, mut ff) = ([0.0; 4], [0.0; 4]);
        ctl.torques_and_feedforward_into(&q, &qd, &mut total, &mut ff)
            .unwrap();
        let g = gravity_from_energy(&ctl, &q);
        for (i, joint) in robot.arms.left.joints.iter().enumerate() {
            assert!((ff[i] - g[i]).abs() < 1e-6, "joint {i}: {ff:?} vs {g:?}");
            let imp = joint.impedance;
            let module = imp.stiffness_nm_per_rad * (imp.neutral_rad - q[i])
                - imp.damping_nms_per_rad * qd[i];
            assert!(module.abs() > 0.01, "joint {i}");
            assert!((ff[i] + module - total[i]).abs() < 1e-9, "joint {i}");
        }
        // Bad input: both zero.
        let (mut total, mut ff) = ([1.0; 4], [1.0; 4]);
        let bad = [0.2, f64::NAN, -0.3, 1.1];
        assert!(
            ctl.torques_and_feedforward_into(&bad, &qd, &mut total, &mut ff)
                .is_err()
        );
        assert_eq!((total, ff), ([0.0; 4], [0.0; 4]));
        assert!(
            ctl.torques_and_feedforward_into(&q, &qd, &mut total, &mut [0.0; 3])
                .is_err()
        );
    }

    #[test]
    fn free_tilt_joint_holds_any_angle_and_only_damps() {
        let ctl = controller();
        for tilt in [-1.2, 0.0, 1.2] {
            let q = [0.0, tilt, 0.0, 0.9];
            let mut tau = [0.0; 4];
            ctl.torques_into(&q, &[0.0, 2.0, 0.0, 0.0], &mut tau)
                .unwrap();
            let g = gravity_from_energy(&ctl, &q);
            // k_tilt = 0: no spring toward any angle, only damping b = 0.15 on its velocity.
            assert!(
                (tau[1] - (g[1] - 0.15 * 2.0)).abs() < 1e-6,
                "{tau:?} vs {g:?}"
            );
        }
    }

    #[test]
    fn spring_and_damper_signs() {
        let mut ctl = controller();
        ctl.set_gravity_compensation(false);
        let mut tau = [0.0; 4];
        ctl.torques_into(&[0.0, 0.0, 0.0, 1.0], &[0.0, 0.0, 0.0, 0.5], &mut tau)
            .unwrap();
        // Elbow 0.1 rad past its 0.9 rest, moving at 0.5 rad/s: 5 (−0.1) − 0.3 · 0.5.
        assert!((tau[3] - (-0.5 - 0.15)).abs() < 1e-12);
    }

    #[test]
    fn torques_are_clamped_and_reported() {
        let mut ctl = controller();
        ctl.set_gravity_compensation(false);
        let mut tau = [0.0; 4];
        let report = ctl
            .torques_into(&[3.0, 0.0, 0.0, 0.9], &[0.0; 4], &mut tau)
            .unwrap();
        // 10 N·m/rad · 3 rad = 30 N·m > 20 N·m limit.
        assert_eq!(tau[0], -20.0);
        assert!(report.is_saturated(0) && !report.is_saturated(3));
    }

    #[test]
    fn bad_inputs_zero_every_torque() {
        let ctl = controller();
        let mut tau = [7.0; 4];
        let err = ctl
            .torques_into(&[0.0; 4], &[0.0, 0.0, f64::INFINITY, 0.0], &mut tau)
            .unwrap_err();
        assert_eq!(
            err,
            ImpedanceFault::NonFiniteInput {
                what: "velocity",
                joint: 2
            }
        );
        assert_eq!(tau, [0.0; 4]);
        let mut tau = [7.0; 4];
        let err = ctl
            .torques_into(&[0.0; 3], &[0.0; 4], &mut tau)
            .unwrap_err();
        assert!(matches!(
            err,
            ImpedanceFault::WrongLength {
                what: "positions",
                ..
            }
        ));
        assert_eq!(tau, [0.0; 4]);
        // Finite but absurd inputs that overflow the law: zero, not NaN.
        let mut tau = [7.0; 4];
        let err = ctl
            .torques_into(&[1e308, 0.0, 0.0, 0.0], &[-1e308, 0.0, 0.0, 0.0], &mut tau)
            .unwrap_err();
        assert_eq!(err, ImpedanceFault::NonFiniteTorque { joint: 0 });
        assert_eq!(tau, [0.0; 4]);
    }

    #[test]
    fn run_time_settings_are_validated() {
        let mut ctl = controller();
        let nan = JointGains {
            stiffness_nm_per_rad: 1.0,
            damping_nms_per_rad: f64::NAN,
        };
        let err = ctl.set_gains(3, nan).unwrap_err();
        assert!(
            matches!(err, GainError::Invalid { field: "damping_nms_per_rad", ref name, .. } if name == "elbow")
        );
        assert!(matches!(
            ctl.set_gains(9, nan),
            Err(GainError::NoSuchJoint { joint: 9, dof: 4 })
        ));
        assert!(ctl.set_reference_rad(3, 5.0).is_err());
        assert!(ctl.set_reference_rad(3, f64::NAN).is_err());
        ctl.set_reference_rad(3, 1.2).unwrap();
        assert_eq!(ctl.reference_rad()[3], 1.2);
    }

    proptest! {
        #[test]
        fn output_is_always_finite_and_within_limits(
            q in prop::array::uniform4(prop::num::f64::ANY),
            qd in prop::array::uniform4(prop::num::f64::ANY),
        ) {
            let ctl = controller();
            let mut tau = [0.0; 4];
            let result = ctl.torques_into(&q, &qd, &mut tau);
            for (i, t) in tau.iter().enumerate() {
                prop_assert!(t.is_finite());
                prop_assert!(t.abs() <= ctl.model().joints()[i].limits.max_torque_nm);
            }
            if result.is_err() {
                prop_assert_eq!(tau, [0.0; 4]);
            }
        }
    }
}

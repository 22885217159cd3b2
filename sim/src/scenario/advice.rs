//! Advice on a valid scenario that will most likely not do what its author meant.
//!
//! A scripted force with no grip on the gripper acts on an arm whose shoulder tilt is free
//! (zero stiffness, gravity compensated: docs/ROBOT.md): the force swings the arm about that
//! joint until the line from the tilt axis to the hand lies along the force, as it swings a
//! hinged stick. A pull along the arm barely moves it; a push, or a force pressing the hand
//! down or lifting it far, would need the arm beyond its tilt stop, so it rests on the stop:
//! the estimator refuses a reading there and the robot hardly moves
//! (docs/SCENARIOS.md, "pushes need the grip"). The scenario is valid (that is what bare
//! forces do, and a test may want it), so this is advice, not an error.

use std::fmt;

use handguide_control::kinematics::ArmModel;
use handguide_protocol::robot::JointRole;
use nalgebra::{Rotation3, Vector3};

use super::{Operator, Scenario};
use crate::people::ForceFrame;

/// The smallest force across the arm, in the shoulder tilt's plane, that is taken to swing
/// it: the gravity-compensated tilt has only damping against it, so any steady force
/// swings it, but below this the hand's motion is lost in the arm's own dynamics.
pub const MIN_SWINGING_FORCE_N: f64 = 0.5;

/// One piece of advice: the scenario field it is about and what will happen.
#[derive(Debug, Clone, PartialEq)]
pub struct Advice {
    /// The field, as in a [`super::ScenarioError`] (`operator.segments[1]`).
    pub field: String,
    /// What will happen and what to do about it.
    pub message: String,
}

impl fmt::Display for Advice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.field, self.message)
    }
}

/// Where a bare force swings an arm's free shoulder tilt to.
#[derive(Debug, Clone, PartialEq)]
pub struct TiltSwing {
    /// The tilt's angle at the arm's home pose.
    pub from_rad: f64,
    /// The tilt's angle at which the line from its axis to the hand lies along the force's
    /// part in the tilt's plane, the arm's sprung joints giving under the force as their
    /// springs do; beyond a stop when the arm comes to rest on it.
    pub to_rad: f64,
    /// The arm at rest under the force: every sprung joint where its spring balances the
    /// force's torque on it, the tilt at `to_rad`, each joint held within its limits.
    pub rest_rad: Vec<f64>,
    /// The force's part in the tilt's plane (across the tilt's axis) at rest.
    pub in_plane_n: f64,
}

/// The most iterations of the rest pose's search ([`tilt_swing`]).
const REST_ITERATIONS: usize = 200;

/// How the force `force_b_n` (in `{B}`) on the hand of `model`, from the joint angles
/// `home_rad`, swings its free shoulder tilt: the arm's static rest under the force, each
/// sprung joint (stiffness > 0) at `neutral + τ / k` with `τ = J_vᵀ f` its share of the
/// force's torque, the tilt turned until the line from its axis to the hand lies along the
/// force (the free joint's only rest that holds), every joint within its limits. Found by
/// relaxed fixed-point iteration from `home_rad`. `None` if the arm has no tilt joint,
/// `home_rad` is not one valid angle per joint, or the hand lies on the tilt's axis.
pub fn tilt_swing(
    model: &ArmModel,
    home_rad: &[f64],
    force_b_n: &Vector3<f64>,
) -> Option<TiltSwing> {
    let tilt = model.joint_index(JointRole::Tilt)?;
    let mut q = home_rad.to_vec();
    let mut swing = TiltSwing {
        from_rad: *home_rad.get(tilt)?,
        to_rad: home_rad[tilt],
        rest_rad: Vec::new(),
        in_plane_n: 0.0,
    };
    for _ in 0..REST_ITERATIONS {
        let poses = model.forward(&q).ok()?;
        let axis = poses.joint_axis(tilt);
        let across = |v: Vector3<f64>| v - axis.into_inner() * axis.dot(&v);
        let reach_m = across(poses.hand_position_m() - poses.joint_origin_m(tilt));
        let force_n = across(*force_b_n);
        if reach_m.norm() < 1e-6 {
            return None;
        }
        // The angle from the reach to the force about the axis: turning the tilt by it
        // (its positive sense is about its axis) turns the reach onto the force.
        let angle_rad = axis
            .dot(&reach_m.cross(&force_n))
            .atan2(reach_m.dot(&force_n));
        swing.to_rad = q[tilt] + angle_rad;
        swing.in_plane_n = force_n.norm();
        let torque_nm = model.hand_jacobian(&poses).linear.transpose() * force_b_n;
        let mut moved_rad = 0.0f64;
        for (i, joint) in model.joints().iter().enumerate() {
            let k = joint.impedance.stiffness_nm_per_rad;
            let want = if i == tilt {
                swing.to_rad
            } else if k > 0.0 {
                joint.impedance.neutral_rad + torque_nm[i] / k
            } else {
                q[i]
            };
            let want = want.clamp(joint.limits.min_rad, joint.limits.max_rad);
            let step = 0.5 * (want - q[i]);
            q[i] += step;
            moved_rad = moved_rad.max(step.abs());
        }
        if moved_rad < 1e-10 {
            break;
        }
    }
    swing.rest_rad = q;
    Some(swing)
}

/// The advice for `scenario` (empty when there is none).
pub fn advise(scenario: &Scenario) -> Vec<Advice> {
    let mut advice = Vec::new();
    let Operator::Scripted { segments, grip, .. } = &scenario.operator else {
        return advice;
    };
    // A grip that holds the gripper's height keeps the arm from swinging.
    if grip.is_some_and(|g| g.stiffness_n_per_m > 0.0) {
        return advice;
    }
    let robot = &scenario.robot;
    for (i, seg) in segments.iter().enumerate() {
        let arm = robot.arms.get(seg.arm);
        let Ok(model) = ArmModel::new(arm, robot.gravity_mps2) else {
            continue;
        };
        let force = Vector3::from(seg.force_n);
        let force_b_n = match seg.frame {
            ForceFrame::Base => force,
            ForceFrame::World => {
                Rotation3::from_axis_angle(&Vector3::z_axis(), -scenario.start.yaw_rad) * force
            }
        };
        let Some(swing) = tilt_swing(&model, &scenario.arm_home_rad, &force_b_n) else {
            continue;
        };
        let Some(tilt) = model.joint_index(JointRole::Tilt) else {
            continue;
        };
        let limits = model.joints()[tilt].limits;
        let stop = if swing.to_rad < limits.min_rad {
            Some(("lower", limits.min_rad))
        } else if swing.to_rad > limits.max_rad {
            Some(("upper", limits.max_rad))
        } else {
            None
        };
        if let (Some((which, stop_rad)), true) = (stop, swing.in_plane_n >= MIN_SWINGING_FORCE_N) {
            let at_start = if seg.frame == ForceFrame::World {
                " (at the start pose)"
            } else {
                ""
            };
            advice.push(Advice {
                field: format!("operator.segments[{i}]"),
                message: format!(
                    "this bare force ({:.1} N across the {} arm{at_start}) swings its free \
                     shoulder tilt from {:.2} rad towards {:.2} rad, past its {which} stop \
                     ({stop_rad:.2} rad): the arm will rest on the stop, the estimator \
                     refuses a reading there and the robot will hardly move. A person's hand \
                     holds the gripper's height: give the operator a grip, e.g. `grip = {{ \
                     stiffness_n_per_m = 300.0, damping_ns_per_m = 30.0 }}` \
                     (docs/SCENARIOS.md)",
                    swing.in_plane_n,
                    seg.arm.as_str(),
                    swing.from_rad,
                    swing.to_rad,
                ),
            });
        }
    }
    advice
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use handguide_protocol::robot::{ArmSide, RobotDescription};

    fn scripted(grip: &str, force_n: [f64; 3], frame: &str) -> String {
        format!(
            r#"
name = "probe"
world = "open"
start_pose = "origin"
duration_s = 3.0
[operator]
kind = "scripted"
{grip}
[[operator.segments]]
arm = "right"
start_s = 0.5
end_s = 3.0
force_n = [{}, {}, {}]
frame = "{frame}"
"#,
            force_n[0], force_n[1], force_n[2]
        )
    }

    fn advice_for(text: &str) -> Vec<Advice> {
        Scenario::from_toml_str(text, None).unwrap().advice()
    }

    #[test]
    fn no_shipped_scenario_needs_advice() {
        for name in Scenario::builtin_names() {
            let s = Scenario::builtin(name).unwrap();
            assert_eq!(s.advice(), [], "{name}");
        }
    }

    #[test]
    fn a_bare_push_is_advised_and_names_the_segment_and_the_stop() {
        let a = advice_for(&scripted("", [-5.0, 0.0, 0.0], "base"));
        assert_eq!(a.len(), 1, "{a:?}");
        assert_eq!(a[0].field, "operator.segments[0]");
        assert!(a[0].message.contains("right arm"), "{}", a[0]);
        assert!(a[0].message.contains("lower stop (-1.40 rad)"), "{}", a[0]);
        assert!(a[0].message.contains("grip"), "{}", a[0]);
    }

    #[test]
    fn a_pull_a_sideways_force_or_a_gripped_push_is_not_advised() {
        for force in [
            [8.0, 0.0, 0.0],
            [6.0, 3.0, -2.0],
            [0.0, 6.0, 0.0],
            [0.0, 0.2, 0.0],
        ] {
            assert_eq!(advice_for(&scripted("", force, "base")), [], "{force:?}");
        }
        let grip = "grip = { stiffness_n_per_m = 300.0, damping_ns_per_m = 30.0 }";
        assert_eq!(advice_for(&scripted(grip, [-5.0, 0.0, 0.0], "base")), []);
    }

    #[test]
    fn a_grip_that_does_not_hold_the_height_does_not_stop_the_advice() {
        let grip = "grip = { stiffness_n_per_m = 0.0, damping_ns_per_m = 30.0, \
                    planar_stiffness_n_per_m = 300.0 }";
        assert_eq!(
            advice_for(&scripted(grip, [-5.0, 0.0, 0.0], "base")).len(),
            1
        );
    }

    #[test]
    fn a_world_frame_force_is_judged_at_the_start_pose() {
        // World +x is straight back for a robot starting turned round: a push.
        let text = scripted("", [5.0, 0.0, 0.0], "world");
        let mut s = Scenario::from_toml_str(&text, None).unwrap();
        assert_eq!(s.advice(), [], "a forward pull at yaw 0");
        s.start.yaw_rad = std::f64::consts::PI;
        let a = s.advice();
        assert_eq!(a.len(), 1, "{a:?}");
        assert!(a[0].message.contains("at the start pose"), "{}", a[0]);
    }

    /// The swing's target against the angle worked out by hand for IRL-1's home pose: upper
    /// arm and forearm 0.25 m each, the elbow at 0.9 rad, so the line from the tilt axis to
    /// the hand is horizontal at a tilt of −0.45 rad and turns with the tilt; a force at `ψ`
    /// above the horizontal in the arm's plane (q > 0 lifts the arm) puts it at `−0.45 + ψ`.
    /// A 1 mN force, so that the springs barely give.
    #[test]
    fn a_light_force_lines_the_reach_up_with_itself() {
        let robot = RobotDescription::irl1();
        let home = super::super::DEFAULT_ARM_HOME_RAD;
        for side in [ArmSide::Left, ArmSide::Right] {
            let model = ArmModel::new(robot.arms.get(side), robot.gravity_mps2).unwrap();
            for psi in [-2.5f64, -1.0, -0.3, 0.0, 0.4, 1.2, 2.8] {
                let f = Vector3::new(psi.cos(), 0.0, psi.sin()) * 1e-3;
                let s = tilt_swing(&model, &home, &f).unwrap();
                assert!((s.from_rad + 0.45).abs() < 1e-12);
                assert!(
                    (s.to_rad - (-0.45 + psi)).abs() < 1e-4,
                    "{side:?} {psi}: {s:?}"
                );
                assert!((s.in_plane_n - 1e-3).abs() < 1e-6);
            }
            // Across the tilt's axis: the pan gives, which turns the tilt's plane a little
            // into the force, but the tilt hardly swings.
            let s = tilt_swing(&model, &home, &Vector3::new(0.0, 6.0, 0.0)).unwrap();
            assert!((s.to_rad - s.from_rad).abs() < 0.05, "{s:?}");
        }
    }

    /// The rest pose is the arm's static equilibrium under the force: at it, every sprung
    /// joint off its limits has `k (q − neutral) = (J_vᵀ f)_i` from the kinematics at that
    /// pose, and the free tilt, off its stops, carries no torque with the hand pulled away
    /// from its axis (the stable rest, not the balanced push).
    #[test]
    fn the_rest_pose_is_the_arm_in_static_equilibrium() {
        use rand::{Rng, SeedableRng};
        let robot = RobotDescription::irl1();
        let home = super::super::DEFAULT_ARM_HOME_RAD;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut checked_free = 0;
        for _ in 0..200 {
            let side = if rng.random_bool(0.5) {
                ArmSide::Left
            } else {
                ArmSide::Right
            };
            let model = ArmModel::new(robot.arms.get(side), robot.gravity_mps2).unwrap();
            let f = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            ) * rng.random_range(1.0..8.0);
            let s = tilt_swing(&model, &home, &f).unwrap();
            let poses = model.forward(&s.rest_rad).unwrap();
            let torque_nm = model.hand_jacobian(&poses).linear.transpose() * f;
            let tilt = model.joint_index(JointRole::Tilt).unwrap();
            for (i, j) in model.joints().iter().enumerate() {
                let q = s.rest_rad[i];
                let on_limit = q <= j.limits.min_rad + 1e-9 || q >= j.limits.max_rad - 1e-9;
                if on_limit {
                    continue;
                }
                if i == tilt {
                    assert!(
                        torque_nm[i].abs() < 1e-6,
                        "{f:?}: tilt torque {}",
                        torque_nm[i]
                    );
                    let reach = poses.hand_position_m() - poses.joint_origin_m(tilt);
                    assert!(reach.dot(&f) > 0.0, "{f:?}: the tilt rests pushed");
                    checked_free += 1;
                } else {
                    let k = j.impedance.stiffness_nm_per_rad;
                    let spring = k * (q - j.impedance.neutral_rad);
                    assert!(
                        (spring - torque_nm[i]).abs() < 1e-6,
                        "{f:?}: joint {i} spring {spring} against {}",
                        torque_nm[i]
                    );
                }
            }
        }
        assert!(checked_free > 50, "{checked_free}");
    }
}

use super::*;
use crate::guide::statics::pose_under_pull;
use crate::params::{ParamAnswer, ParamRequest, answer, set_request};
use nalgebra::Vector3;

const MS: u64 = 1_000_000;
const LEVEL: f64 = -0.45;

/// The default core with the linear law, so that each step's command is that step's
/// estimate (the admittance's dynamics are `handguide_control::guidance`'s tests).
fn core() -> GuideCore {
    let mut c = GuideCore::new(&RobotDescription::irl1(), GuideCoreConfig::default()).unwrap();
    c.set_param("guidance.mapping", &ParamValue::Text("linear".into()))
        .unwrap();
    c
}

fn js(side: ArmSide, q: Vec<f64>, stamp: u64) -> JointState {
    let n = q.len();
    JointState {
        header: Header::new(NodeName::new("arm").unwrap(), 0, stamp),
        side,
        position_rad: q.into_iter().collect(),
        velocity_radps: std::iter::repeat_n(0.0, n).collect(),
        torque_nm: std::iter::repeat_n(0.0, n).collect(),
    }
}

fn pulled(side: ArmSide, tilt: f64, f: Vector3<f64>) -> Vec<f64> {
    let robot = RobotDescription::irl1();
    pose_under_pull(robot.arms.get(side), robot.gravity_mps2, tilt, f)
        .unwrap()
        .0
}

fn rest(side: ArmSide) -> Vec<f64> {
    pulled(side, LEVEL, Vector3::zeros())
}

fn fwd(n: f64) -> Vector3<f64> {
    Vector3::new(n, 0.0, 0.0)
}

/// Both arms pulled forward go straight; one arm alone goes straight too with one-handed
/// guiding (the default: a leash at the hand), and yaws away from the held side with the
/// paper's full moment (`guidance.one_hand_ratio = 0`; docs/DESIGN.md §4.7), the right arm
/// mirroring the left.
#[test]
fn both_pulled_forward_go_straight_one_arm_straight_or_as_a_cart() {
    let mut c = core();
    let t = 1_000 * MS;
    c.on_joint_state(
        &js(ArmSide::Left, pulled(ArmSide::Left, LEVEL, fwd(15.0)), t),
        t,
    );
    c.on_joint_state(
        &js(ArmSide::Right, pulled(ArmSide::Right, LEVEL, fwd(15.0)), t),
        t,
    );
    let both = c.step(t).cmd.unwrap();
    assert!(both.x_mps > 0.1, "{both:?}");
    assert!(both.yaw_radps.abs() < 1e-6, "{both:?}");
    let one_arm = |c: &mut GuideCore, k: u64| {
        let t = t + k * MS;
        c.on_joint_state(&js(ArmSide::Right, rest(ArmSide::Right), t), t);
        c.on_joint_state(
            &js(ArmSide::Left, pulled(ArmSide::Left, LEVEL, fwd(15.0)), t),
            t,
        );
        let left = c.step(t).cmd.unwrap();
        c.on_joint_state(&js(ArmSide::Left, rest(ArmSide::Left), t + MS), t + MS);
        c.on_joint_state(
            &js(
                ArmSide::Right,
                pulled(ArmSide::Right, LEVEL, fwd(15.0)),
                t + MS,
            ),
            t + MS,
        );
        let right = c.step(t + MS).cmd.unwrap();
        assert!(
            (right.x_mps - left.x_mps).abs() < 1e-9,
            "{left:?} {right:?}"
        );
        assert!((right.yaw_radps + left.yaw_radps).abs() < 1e-9);
        left
    };
    // One hand: straight ahead.
    let leash = one_arm(&mut c, 10);
    assert!(
        leash.x_mps > 0.03 && leash.yaw_radps.abs() < 1e-3,
        "{leash:?}"
    );
    // The paper's moment: forward and clockwise.
    c.set_param("guidance.one_hand_ratio", &ParamValue::F64(0.0))
        .unwrap();
    let cart = one_arm(&mut c, 20);
    assert!(cart.x_mps > 0.03 && cart.yaw_radps < -0.01, "{cart:?}");
}

#[test]
fn stale_arms_contribute_nothing_and_both_stale_publish_nothing() {
    let mut c = core();
    let t = 1_000 * MS;
    c.on_joint_state(
        &js(ArmSide::Left, pulled(ArmSide::Left, LEVEL, fwd(15.0)), t),
        t,
    );
    c.on_joint_state(
        &js(ArmSide::Right, pulled(ArmSide::Right, LEVEL, fwd(15.0)), t),
        t,
    );
    let both = c.step(t + 50 * MS).cmd.unwrap();
    assert!(both.x_mps > 0.0);
    // Refresh only the right arm, now at rest: the stale left pull is ignored.
    let t2 = t + 40 * MS;
    c.on_joint_state(&js(ArmSide::Right, rest(ArmSide::Right), t2), t2);
    let out = c.step(t + 51 * MS);
    assert_eq!(out.cmd, Some(Twist2::ZERO));
    assert!(out.wrenches[0].is_none() && out.wrenches[1].is_some());
    // Both stale: nothing.
    let out = c.step(t2 + 51 * MS);
    assert_eq!(out.cmd, None);
    assert!(out.wrenches.iter().all(Option::is_none));
    // A delayed message cannot extend its life: stamped long ago, received now.
    let t3 = t2 + 500 * MS;
    c.on_joint_state(
        &js(
            ArmSide::Left,
            pulled(ArmSide::Left, LEVEL, fwd(15.0)),
            t3 - 60 * MS,
        ),
        t3,
    );
    assert_eq!(c.step(t3).cmd, None);
    // Positions the estimator refuses (wrong length): a fresh arm that gives zero.
    c.on_joint_state(&js(ArmSide::Left, vec![0.0; 3], t3), t3);
    assert_eq!(c.step(t3).cmd, Some(Twist2::ZERO));
    assert_eq!(c.counters().get("guide.estimate_errors"), 1);
}

#[test]
fn tilting_the_arm_up_fades_the_command() {
    let mut c = core();
    let t = 1_000 * MS;
    let mut x = Vec::new();
    for tilt in [LEVEL, 0.0, 0.5, 0.9] {
        c.on_joint_state(
            &js(ArmSide::Left, pulled(ArmSide::Left, tilt, fwd(15.0)), t),
            t,
        );
        c.on_joint_state(
            &js(ArmSide::Right, pulled(ArmSide::Right, tilt, fwd(15.0)), t),
            t,
        );
        x.push(c.step(t).cmd.unwrap().x_mps);
    }
    assert!(x.windows(2).all(|w| w[1] <= w[0]), "{x:?}");
    assert!(x[3] < 0.2 * x[0], "{x:?}");
}

#[test]
fn parameters_go_through_the_setters() {
    let mut c = core();
    let kf = RobotDescription::irl1().guidance.k_f_m_per_ns;
    let get = |c: &mut GuideCore, n: &str| match answer(c, &ParamRequest::Get(Some(n.into()))) {
        ParamAnswer::Replies(r) => r[0].clone(),
        ParamAnswer::Error(e) => panic!("{e}"),
    };
    let set = |c: &mut GuideCore, n: &str, v: ParamValue| match answer(
        c,
        &ParamRequest::Set(set_request(NodeName::new("t").unwrap(), 0, 0, n, v)),
    ) {
        ParamAnswer::Replies(r) => r[0].clone(),
        ParamAnswer::Error(e) => panic!("{e}"),
    };
    assert_eq!(
        get(&mut c, "guidance.k_f_m_per_ns").1,
        Some(ParamValue::F64(kf))
    );
    // Every listed name reads back.
    for n in c.param_names() {
        assert!(get(&mut c, &n).1.is_some(), "{n}");
    }
    assert!(
        c.param_names()
            .contains(&"estimator.left.elbow.stiffness_nm_per_rad".into())
    );
    assert!(
        get(&mut c, "estimator.left.shoulder_tilt.stiffness_nm_per_rad")
            .1
            .is_none()
    );
    let r = set(&mut c, "guidance.k_f_m_per_ns", ParamValue::F64(-1.0));
    assert_eq!((r.1, r.2.is_some()), (Some(ParamValue::F64(kf)), true));
    let r = set(&mut c, "estimator.mode", ParamValue::Text("exact".into()));
    assert_eq!(r.2, None);
    assert_eq!(
        c.estimator(ArmSide::Right).mode(),
        EstimatorMode::ExactLeastSquares
    );
    assert!(
        set(&mut c, "estimator.mode", ParamValue::Text("magic".into()))
            .2
            .is_some()
    );
    assert!(
        set(&mut c, "guidance.max_linear_mps", ParamValue::F64(0.9))
            .2
            .is_some()
    );
    assert_eq!(
        set(&mut c, "guidance.max_linear_mps", ParamValue::F64(0.3)).2,
        None
    );
    assert_eq!(c.guidance_config().limits.max_linear_mps, 0.3);
    assert_eq!(
        set(&mut c, "guidance.spin", ParamValue::Bool(false)).2,
        None
    );
    assert_eq!(c.guidance_config().spin_tilt_threshold_rad, None);
    assert_eq!(
        set(
            &mut c,
            "guidance.min_turning_radius_m",
            ParamValue::F64(0.0)
        )
        .2,
        None
    );
    assert_eq!(c.guidance_config().limits.min_turning_radius_m, None);
    assert_eq!(
        set(
            &mut c,
            "guidance.mapping",
            ParamValue::Text("admittance".into())
        )
        .2,
        None
    );
    assert!(matches!(
        c.guidance_config().mapping,
        VelocityMapping::Admittance(_)
    ));
    // k_f = 0 cannot have a matching admittance: refused, k_f unchanged.
    assert!(
        set(&mut c, "guidance.k_f_m_per_ns", ParamValue::F64(0.0))
            .2
            .is_some()
    );
    assert_eq!(c.guidance_config().k_f_m_per_ns, kf);
    let r = set(
        &mut c,
        "estimator.right.elbow.stiffness_nm_per_rad",
        ParamValue::F64(6.0),
    );
    assert_eq!(r.1, Some(ParamValue::F64(6.0)));
    assert!(
        set(&mut c, "guidance.nope", ParamValue::F64(1.0))
            .2
            .is_some()
    );
}

#[test]
fn a_gain_set_switches_gains_deadbands_and_mapping_at_once() {
    let robot = RobotDescription::irl1();
    let paper = robot.gain_set("paper").unwrap();
    let mut c = GuideCore::new(&robot, GuideCoreConfig::default()).unwrap();
    let set =
        |c: &mut GuideCore, v: &str| c.set_param("guidance.gain_set", &ParamValue::Text(v.into()));
    // The default: the description's [guidance], an admittance.
    assert_eq!(
        c.get_param("guidance.gain_set"),
        Some(ParamValue::Text("default".into()))
    );
    assert!(matches!(
        c.guidance_config().mapping,
        VelocityMapping::Admittance(_)
    ));
    // The paper's: Table II, the linear law.
    set(&mut c, "paper").unwrap();
    let g = *c.guidance_config();
    assert_eq!(
        (
            g.k_f_m_per_ns,
            g.k_tau_rad_per_nms,
            g.deadband_force_n,
            g.deadband_torque_nm
        ),
        (0.03, 0.08, paper.deadband_force_n, paper.deadband_torque_nm)
    );
    assert_eq!(g.mapping, VelocityMapping::Linear);
    assert_eq!(
        c.get_param("guidance.gain_set"),
        Some(ParamValue::Text("paper".into()))
    );
    // A pull now maps by eq. 9: both arms 15 N forward at the level pose.
    let t = 1_000 * MS;
    for side in ArmSide::BOTH {
        c.on_joint_state(&js(side, pulled(side, LEVEL, fwd(5.0)), t), t);
    }
    let step = c.step(t);
    let fx: f64 = step
        .wrenches
        .iter()
        .flatten()
        .map(|w| w.force_base_n[0])
        .sum();
    assert!(
        (step.cmd.unwrap().x_mps - 0.03 * fx).abs() < 1e-9,
        "{step:?}"
    );
    // An unknown set is refused, naming the sets; nothing changes.
    let e = set(&mut c, "fast").unwrap_err().to_string();
    assert!(e.contains("default, paper"), "{e}");
    assert_eq!(c.guidance_config().k_f_m_per_ns, 0.03);
    // Back to the default, the admittance with the description's virtual body.
    set(&mut c, "default").unwrap();
    let g = *c.guidance_config();
    assert_eq!(g.k_f_m_per_ns, robot.guidance.k_f_m_per_ns);
    let a = robot.guidance.admittance.unwrap();
    match g.mapping {
        VelocityMapping::Admittance(p) => {
            assert_eq!(p.mass_kg, a.mass_kg);
            assert_eq!(p.yaw_inertia_kgm2, a.yaw_inertia_kgm2);
            assert!((p.damping_ns_per_m - 1.0 / g.k_f_m_per_ns).abs() < 1e-12);
        }
        VelocityMapping::Linear => panic!("{g:?}"),
    }
}

/// The guide's own clock jumps while both arms are pulled: it never commands from a pull it
/// cannot date, and it is not frozen (fresh joint states on the new time base command again).
#[test]
fn a_guide_whose_clock_jumps_never_commands_from_an_undatable_pull_and_recovers() {
    let mut g = GuideLoop::new(core(), 20 * MS);
    let pull = |g: &mut GuideLoop, stamp: u64, now: u64| {
        for side in ArmSide::BOTH {
            let bytes =
                handguide_protocol::codec::encode(&js(side, pulled(side, LEVEL, fwd(15.0)), stamp))
                    .unwrap();
            g.on_joint_state(side, &bytes, now);
        }
    };
    let t = 1_000 * MS;
    pull(&mut g, t, t);
    assert!(g.step(t).cmd.is_some_and(|c| c.x_mps > 0.05));
    // Backward by 0.5 s: the accepted pull was taken in "after" now, its age unknown.
    // With a saturating age it stayed fresh for 0.5 s and the guide kept commanding it
    // (until its clock reached the pull's time again).
    let back = t - 500 * MS;
    for k in 0..50 {
        assert!(
            g.step(back + k * 10 * MS).cmd.is_none(),
            "commanded at +{k}0 ms"
        );
    }
    // Joint states stamped on the arm's clock (0.5 s ahead now) are refused as future.
    let now = back + 600 * MS;
    pull(&mut g, now + 500 * MS, now);
    assert!(g.step(now).cmd.is_none());
    assert!(g.counters().get("rx.future") >= 2);
    // The arm's clock steps back too (the clocks agree again): commanding again.
    pull(&mut g, now + 10 * MS, now + 10 * MS);
    assert!(g.step(now + 10 * MS).cmd.is_some_and(|c| c.x_mps > 0.05));
    // Forward by 1 s: the pull is 1 s old, nothing is commanded; joint states stamped
    // 1 s behind are refused as stale; fresh ones command again.
    let fwd_t = now + 1_010 * MS;
    assert!(g.step(fwd_t).cmd.is_none());
    pull(&mut g, fwd_t - 1_000 * MS, fwd_t);
    assert!(g.step(fwd_t).cmd.is_none());
    assert!(g.counters().get("rx.stale") >= 2);
    pull(&mut g, fwd_t + 10 * MS, fwd_t + 10 * MS);
    assert!(g.step(fwd_t + 10 * MS).cmd.is_some_and(|c| c.x_mps > 0.05));
}

/// The left arm at the tilt `LEVEL` with its roll held on the −0.8 rad stop and the pan and
/// elbow springs (at rest references) balancing the admissible part of `pull_n`: a fixed
/// point of `q_i = q_rest,i + (J_v,iᵀ f)_i / k_i` on those two joints (damped iteration). Returns the angles and
/// the force applied.
fn pulled_onto_roll_stop(pull_n: Vector3<f64>) -> (Vec<f64>, Vector3<f64>) {
    use handguide_control::kinematics::ArmModel;
    let robot = RobotDescription::irl1();
    let arm = &robot.arms.left;
    let model = ArmModel::new(arm, robot.gravity_mps2).unwrap();
    let k: Vec<f64> = arm
        .joints
        .iter()
        .map(|j| j.impedance.stiffness_nm_per_rad)
        .collect();
    let mut q = vec![0.0, LEVEL, -0.8, 0.9];
    let mut f = Vector3::zeros();
    for _ in 0..2000 {
        let jac = model.hand_jacobian(&model.forward(&q).unwrap()).linear;
        let c = jac.column(1).normalize();
        f = pull_n - c * c.dot(&pull_n);
        let tau = jac.transpose() * f;
        // Damped: the plain iteration overshoots at this pull.
        q[0] += 0.2 * (tau[0] / k[0] - q[0]);
        q[3] += 0.2 * (0.9 + tau[3] / k[3] - q[3]);
    }
    let jac = model.hand_jacobian(&model.forward(&q).unwrap()).linear;
    let tau = jac.transpose() * f;
    assert!((tau[0] - k[0] * q[0]).abs() < 1e-9, "not converged");
    assert!((tau[3] - k[3] * (q[3] - 0.9)).abs() < 1e-9, "not converged");
    // The roll presses into its stop: the hand's roll torque is below the spring's.
    assert!(
        tau[2] < k[2] * -0.8,
        "the pull does not press the roll onto its stop: {} N·m",
        tau[2]
    );
    (q, f)
}

#[test]
fn why_an_arm_gives_no_force_is_counted_and_a_spring_on_its_stop_is_read_past() {
    let mut c = core();
    let t = 1_000 * MS;
    // The tilt on its upper stop: no force can be read (the stop takes the moment).
    c.on_joint_state(&js(ArmSide::Left, vec![0.05, 1.6, 0.0, 0.9], t), t);
    let out = c.step(t);
    let w = out.wrenches[0].as_ref().unwrap();
    assert!(!w.valid && w.force_base_n == [0.0; 3]);
    let reason = handguide_control::estimator::InvalidReason::JointAtLimit {
        joint: 1,
        role: JointRole::Tilt,
        position_rad: 1.6,
        limit_rad: 1.6,
    };
    let name = format!("guide.estimate_invalid.{}", reason.word());
    assert_eq!(c.counters().get(&name), 1, "{:?}", c.counters());
    // The roll at rest on its stop, nobody pulling: the spring would lift it off, so it is
    // not resting there under no force; refused too.
    c.on_joint_state(
        &js(ArmSide::Left, vec![0.0, LEVEL, -0.8, 0.9], t + MS),
        t + MS,
    );
    assert!(!c.step(t + MS).wrenches[0].as_ref().unwrap().valid);
    assert_eq!(c.counters().get(&name), 2);
    // A pull back and inward presses the roll onto its stop: read past it, exactly.
    let (q, f) = pulled_onto_roll_stop(Vector3::new(-25.0, 40.0, 0.0));
    c.on_joint_state(&js(ArmSide::Left, q, t + 2 * MS), t + 2 * MS);
    let out = c.step(t + 2 * MS);
    let w = out.wrenches[0].as_ref().unwrap();
    assert!(w.valid);
    let read = Vector3::from(w.force_base_n);
    assert!((read - f).norm() < 1e-6 * f.norm(), "{read:?} for {f:?}");
    assert_eq!(c.counters().get("guide.estimate_read_past_stop"), 1);
    assert_ne!(out.cmd, Some(Twist2::ZERO), "the pull moves the robot");
    assert_eq!(c.counters().get(&name), 2);
    // A 40 N push straight back along the arm buckles it onto its pan and roll stops (the
    // pose the estimator's ground truth finds for it, elbow at 1.534 rad): one spring left,
    // nothing to read past, so the springs' saturated reading, which points back.
    c.on_joint_state(
        &js(ArmSide::Left, vec![1.2, LEVEL, -0.8, 1.534], t + 3 * MS),
        t + 3 * MS,
    );
    let out = c.step(t + 3 * MS);
    let w = out.wrenches[0].as_ref().unwrap();
    let read = Vector3::from(w.force_base_n);
    assert!(w.valid && read.x < -20.0 && read.norm() < 40.0, "{read:?}");
    assert_eq!(c.counters().get("guide.estimate_saturated"), 1);
    assert!(out.cmd.is_some_and(|v| v.x_mps < 0.0), "{:?}", out.cmd);
    assert_eq!(c.counters().get(&name), 2);
}

/// `guidance.hold_when_idle`: by default a fresh arm nobody pulls gives zero commands (the
/// guide holds the base); switched off, nothing until a pull, which commands at once, and
/// nothing again once the robot the admittance carried on has come to rest.
#[test]
fn an_idle_guide_holds_the_base_by_default_and_yields_it_when_told() {
    // The default mapping (the admittance), as deployed.
    let mut c = GuideCore::new(&RobotDescription::irl1(), GuideCoreConfig::default()).unwrap();
    assert_eq!(
        c.get_param("guidance.hold_when_idle"),
        Some(ParamValue::Bool(true))
    );
    let mut t = 1_000 * MS;
    let feed = |c: &mut GuideCore, q: &dyn Fn(ArmSide) -> Vec<f64>, t: u64| {
        for side in ArmSide::BOTH {
            c.on_joint_state(&js(side, q(side), t), t);
        }
    };
    feed(&mut c, &rest, t);
    assert_eq!(c.step(t).cmd, Some(Twist2::ZERO));
    c.set_param("guidance.hold_when_idle", &ParamValue::Bool(false))
        .unwrap();
    t += 10 * MS;
    feed(&mut c, &rest, t);
    let out = c.step(t);
    assert_eq!(out.cmd, None, "idle and yielding: no command");
    assert!(
        out.wrenches.iter().all(Option::is_some),
        "the wrenches still go out"
    );
    // A pull: a command at the first step.
    t += 10 * MS;
    feed(&mut c, &|s| pulled(s, LEVEL, fwd(15.0)), t);
    let first = c.step(t).cmd.expect("a pull commands at once");
    assert!(first.x_mps >= IDLE_LINEAR_MPS, "{first:?}");
    for _ in 0..50 {
        t += 10 * MS;
        feed(&mut c, &|s| pulled(s, LEVEL, fwd(15.0)), t);
        assert!(c.step(t).cmd.is_some());
    }
    // Released: the admittance carries on, slowing, then yields.
    let mut yielded_after = None;
    for k in 0..1000 {
        t += 10 * MS;
        feed(&mut c, &rest, t);
        if c.step(t).cmd.is_none() {
            yielded_after = Some(k);
            break;
        }
    }
    let k = yielded_after.expect("a released guide yields the base");
    assert!(k > 0, "the robot in motion is not dropped at once");
    assert!(c.counters().get("guide.steps_yielded") >= 2);
    assert!(
        c.set_param("guidance.hold_when_idle", &ParamValue::F64(1.0))
            .is_err()
    );
}

/// The arm's rest angle moved (`impedance.left.shoulder_pan.reference_rad` on the arm node):
/// the arm then rests at 0.5 rad with nobody pulling. Read from the description's rest angle
/// that is a 5 N·m deflection, a phantom pull that drives the base; the guide's own
/// `estimator.<side>.<joint>.reference_rad`, set to the same value, reads nothing. Values
/// outside the joint's limits are refused and change nothing.
#[test]
fn the_estimators_rest_angle_follows_the_arm_or_a_resting_arm_reads_as_a_pull() {
    let mut c = core();
    let t = 1_000 * MS;
    let name = "estimator.left.shoulder_pan.reference_rad";
    assert!(c.param_names().contains(&name.to_owned()));
    assert_eq!(c.get_param(name), Some(ParamValue::F64(0.0)));
    let rest = vec![0.5, LEVEL, 0.0, 0.9];
    c.on_joint_state(&js(ArmSide::Left, rest.clone(), t), t);
    let phantom = Vector3::from(c.step(t).wrenches[0].as_ref().unwrap().force_base_n);
    assert!(phantom.norm() > 5.0, "{phantom:?}");
    c.set_param(name, &ParamValue::F64(0.5)).unwrap();
    assert_eq!(c.get_param(name), Some(ParamValue::F64(0.5)));
    c.on_joint_state(&js(ArmSide::Left, rest, t + MS), t + MS);
    let read = Vector3::from(c.step(t + MS).wrenches[0].as_ref().unwrap().force_base_n);
    assert!(read.norm() < 1e-9, "{read:?}");
    for bad in [1.3, f64::NAN] {
        assert!(c.set_param(name, &ParamValue::F64(bad)).is_err());
    }
    assert_eq!(c.get_param(name), Some(ParamValue::F64(0.5)));
    assert!(
        c.set_param(
            "estimator.left.shoulder_tilt.reference_rad",
            &ParamValue::F64(0.1)
        )
        .is_err(),
        "the free tilt has no rest angle to read from"
    );
}

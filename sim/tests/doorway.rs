//! End-to-end runs of the built-in scenarios through the node cores in process (the
//! runner): the paper's doorway task with the guide and with the gamepad, the scripted
//! pulls that check the "cart on castors" behaviour, faults, and determinism.

#![allow(missing_docs, clippy::unwrap_used)]

use std::hash::{DefaultHasher, Hash, Hasher};

use handguide_sim::runner::{RunSummary, Runner, Snapshot};
use handguide_sim::scenario::Scenario;

fn run(name: &str) -> RunSummary {
    let scenario = Scenario::builtin(name).unwrap();
    Runner::new(&scenario).unwrap().run()
}

fn run_text(text: &str) -> RunSummary {
    let scenario = Scenario::from_toml_str(text, None).unwrap();
    Runner::new(&scenario).unwrap().run()
}

fn assert_doorway_done(s: &RunSummary) {
    assert!(s.completed, "{}", s.to_text());
    let regions: Vec<&str> = s.visits.iter().map(|v| v.region.as_str()).collect();
    assert_eq!(regions, ["goal", "return_goal"], "{}", s.to_text());
    assert!(s.visits[0].t_s < s.visits[1].t_s);
    assert_eq!(s.collisions, 0, "{}", s.to_text());
    assert!(s.min_clearance_m > 0.0 && s.min_clearance_with_arms_m > 0.0);
    assert!(s.duration_s.is_finite() && (10.0..120.0).contains(&s.duration_s));
    // Back in the hallway facing away from the door.
    assert!(
        s.final_pose.y_m < 1.5 && s.final_pose.yaw_rad < -1.0,
        "{}",
        s.to_text()
    );
    assert!(s.path_length_m > 7.0, "{}", s.to_text());
}

#[test]
fn doorway_with_the_guide_goes_through_the_door_and_back() {
    let s = run("doorway");
    assert_doorway_done(&s);
    assert!(s.peak_force_n > 0.0 && s.peak_force_n <= 40.0 + 1e-9);
    // A light touch: the default participant (comfortable pull 10 N) pulls at most 15 N per
    // gripper on average (measured 10.6 N, release and debug alike).
    assert!(s.mean_force_n <= 15.0, "{}", s.to_text());
    // No slower than the gamepad condition (the paper's reference), with no stop.
    let pad = run("doorway-gamepad");
    assert!(
        s.duration_s <= pad.duration_s,
        "{}\n{}",
        s.to_text(),
        pad.to_text()
    );
    assert_eq!(s.reorientation_stops, 0, "{}", s.to_text());
}

/// The doorway with the paper's condition: its estimator and Table II's gains.
fn paper_condition(text: &str) -> String {
    text.replacen(
        "duration_s =",
        "estimator_mode = \"paper\"\ngain_set = \"paper\"\nduration_s =",
        1,
    )
}

/// RMS yaw jerk (`RunSummary::yaw_jerk_rms_radps3`) below which the doorway shows no limit
/// cycle: the default set measures 5.6 rad/s³ (seed 1), the paper's condition, sawing at
/// about 1 Hz through the room, 43.3 rad/s³.
const SMOOTH_YAW_JERK_RADPS3: f64 = 12.0;
/// The same for the planar jerk: default 2.9 m/s³, paper 11.1 m/s³.
const SMOOTH_JERK_MPS3: f64 = 5.0;

#[test]
fn the_default_set_walks_the_doorway_smoothly_and_the_papers_saws() {
    let text = Scenario::builtin_text("doorway").unwrap();
    let ours = run_text(text);
    let paper = run_text(&paper_condition(text));
    assert_doorway_done(&ours);
    assert_doorway_done(&paper);
    assert!(
        ours.yaw_jerk_rms_radps3 < SMOOTH_YAW_JERK_RADPS3 && ours.jerk_rms_mps3 < SMOOTH_JERK_MPS3,
        "{}",
        ours.to_text()
    );
    // The bound tells the two apart: the paper's condition is well above it.
    assert!(
        paper.yaw_jerk_rms_radps3 > 2.0 * SMOOTH_YAW_JERK_RADPS3
            && paper.jerk_rms_mps3 > SMOOTH_JERK_MPS3,
        "{}",
        paper.to_text()
    );
    // And the paper's estimator reads a 40 N pull at a quarter of its size.
    assert!(paper.peak_estimated_force_n < 0.3 * paper.peak_force_n);
    assert!(paper.duration_s > ours.duration_s);
}

#[test]
fn the_paper_condition_needs_twice_the_pull_and_twice_the_time() {
    // The same participant, who pulls harder while the robot lags their pace: 10.6 N and
    // 26.6 s with the default set, 25.6 N and 57.4 s with the paper's (its estimator reads a
    // pull at a quarter of its size and saturates near 7.5 N per arm).
    let text = Scenario::builtin_text("doorway").unwrap();
    let ours = run_text(text);
    let paper = run_text(&paper_condition(text));
    assert_doorway_done(&paper);
    assert!(
        paper.mean_force_n > 2.0 * ours.mean_force_n,
        "{}\n{}",
        ours.to_text(),
        paper.to_text()
    );
    assert!(paper.duration_s > 2.0 * ours.duration_s);
}

#[test]
fn sampled_participants_all_walk_the_doorway() {
    let text = Scenario::builtin_text("doorway").unwrap().replace(
        "path = \"guide\"\n",
        "path = \"guide\"\nsample_params = true\n",
    );
    let pad = run("doorway-gamepad");
    let mut mean_pull_n = 0.0;
    for seed in 1..=8 {
        let scenario = Scenario::from_toml_str(&text, None)
            .unwrap()
            .with_seed(seed)
            .unwrap();
        let s = Runner::new(&scenario).unwrap().run();
        assert_doorway_done(&s);
        assert!(
            s.duration_s <= pad.duration_s,
            "seed {seed}\n{}",
            s.to_text()
        );
        // Each at their own comfortable pull (6–14 N), a fast walker pulling harder for
        // longer while the robot lags: 8.2–16.3 N measured over seeds 1–20, 11.1 N on
        // average.
        assert!(s.mean_force_n <= 20.0, "seed {seed}\n{}", s.to_text());
        mean_pull_n += s.mean_force_n / 8.0;
        assert!(
            s.yaw_jerk_rms_radps3 < SMOOTH_YAW_JERK_RADPS3,
            "seed {seed}\n{}",
            s.to_text()
        );
    }
    assert!(
        mean_pull_n <= 15.0,
        "mean over the participants {mean_pull_n} N"
    );
}

#[test]
fn letting_go_stops_the_robot_within_a_second_and_a_half() {
    // 8 N on each gripper until 4.5 s, then nothing: the admittance brakes (release time
    // constant 0.3 s) instead of coasting on its own 1.2 s (0.57 m); measured: still
    // (< 1 cm/s) 1.26 s and 0.20 m after letting go (the linear law: 0.6 s, 0.14 m).
    // (The built-in `let-go`; through the nodes in tests/one_stack.rs.)
    let scenario = Scenario::builtin("let-go").unwrap();
    let mut runner = Runner::new(&scenario).unwrap();
    let (mut x_release, mut stopped_at) = (None, None);
    let summary = runner.run_with(&mut |s: &Snapshot| {
        if s.t_s >= 4.5 && x_release.is_none() {
            assert!(s.body_twist.x_mps > 0.4, "{:?}", s.body_twist);
            x_release = Some(s.pose.x_m);
        }
        if s.t_s > 4.5 && stopped_at.is_none() && s.body_twist.x_mps.abs() < 0.01 {
            stopped_at = Some((s.t_s, s.pose.x_m));
        }
    });
    let (t, x) = stopped_at.unwrap();
    assert!(t < 4.5 + 1.5, "stopped at {t} s");
    assert!(x - x_release.unwrap() < 0.25, "{}", summary.to_text());
}

#[test]
fn a_raised_arm_pushed_round_turns_the_robot_on_the_spot_at_the_spin_gain() {
    // The left arm lifted over the shoulder and pushed 10 cm outward (the hand behind the
    // shoulder: round the pan axis, clockwise) and held: the robot turns on the spot. Ground
    // truth: the force the hand applies and where the gripper is relative to the pan axis
    // (the plant's state), so the push round the axis is `(r × f)_z / |r|`; the guide reads
    // it from the pan spring's deflection and its own kinematics. Measured: 7.6 N applied,
    // 5.7 N of it round the axis at a 14 cm lever, −0.170 rad/s.
    let scenario = Scenario::builtin("spin-raised-arm").unwrap();
    let robot = scenario.robot.clone();
    let gain = robot.guidance.spin_gain_radps_per_n;
    let pan_b = robot.arms.left.base_from_arm0.xyz_m;
    let mut runner = Runner::new(&scenario).unwrap();
    let (mut held, mut still, mut start) = (0, 0, None);
    let summary = runner.run_with(&mut |s: &Snapshot| {
        if s.t_s >= 3.5 {
            // Lifted (the lift itself guides the robot a little until the tilt passes the
            // spin threshold, and it brakes to a stop by 3.5 s): from then on, only the wheels' steering to their
            // tangential headings moves the centre (5 mm), and nothing while it turns.
            let v = s.body_twist.linear_speed_mps();
            assert!(v < 0.02, "translating at {v} m/s at {} s", s.t_s);
        }
        if s.t_s >= 4.5 {
            let start = *start.get_or_insert((s.pose.x_m, s.pose.y_m));
            let moved = (s.pose.x_m - start.0).hypot(s.pose.y_m - start.1);
            assert!(moved < 1e-3, "translated {moved} m at {} s", s.t_s);
        }
        if (4.5..6.5).contains(&s.t_s) {
            held += 1;
            let pan = s
                .pose
                .world_from_body(nalgebra::Point2::new(pan_b[0], pan_b[1]));
            let g = s.gripper_world_m[0];
            let r = nalgebra::Vector2::new(g.x - pan.x, g.y - pan.y);
            let f = s.force_world_n[0].unwrap();
            let push_n = (r.x * f.y - r.y * f.x) / r.norm();
            assert!(
                push_n < -5.0,
                "{push_n} N round the pan axis at {} s",
                s.t_s
            );
            let want = gain * push_n;
            let w = s.body_twist.yaw_radps;
            assert!(
                (w - want).abs() < 0.05 * want.abs(),
                "{w} rad/s at {} s, the spin gain asks {want} ({push_n} N)",
                s.t_s
            );
        }
        if s.t_s > 8.5 {
            // Brought back and let go at 7.0 s: stopped.
            still += 1;
            assert!(s.body_twist.yaw_radps.abs() < 1e-3, "{:?}", s.body_twist);
        }
    });
    assert!(held > 1900 && still > 400);
    assert_eq!(summary.reorientation_stops, 0, "{}", summary.to_text());
    assert!(summary.final_pose.yaw_rad < -0.5, "{}", summary.to_text());
}

#[test]
fn doorway_with_the_gamepad_goes_through_the_door_and_back() {
    let s = run("doorway-gamepad");
    assert_doorway_done(&s);
    assert_eq!(s.peak_force_n, 0.0);
}

#[test]
fn equal_pulls_on_both_arms_go_straight() {
    let s = run("pull-both-forward");
    assert!(s.completed);
    assert!(s.final_pose.x_m > 0.2, "{}", s.to_text());
    assert!(s.final_pose.y_m.abs() < 0.01, "{}", s.to_text());
    assert!(s.final_pose.yaw_rad.abs() < 0.01, "{}", s.to_text());
    assert_eq!(s.reorientation_stops, 0);
}

/// One gripper pulled straight ahead: one-handed guiding (the default) takes the pull as a
/// leash at the hand would, straight ahead; the paper's full moment (`one_hand = false`)
/// yaws the robot away from the held side, as the lateral lever of a forward pull says.
#[test]
fn one_arm_pulled_forward_goes_straight_and_the_papers_moment_turns_it_away() {
    let left = run("pull-left-forward");
    let right = run("pull-right-forward");
    // Measured: 1.24 m ahead, 1 cm aside, 0.007 rad of yaw.
    for s in [&left, &right] {
        assert!(s.final_pose.x_m > 1.0, "{}", s.to_text());
        assert!(s.final_pose.yaw_rad.abs() < 0.02, "{}", s.to_text());
        assert!(s.final_pose.y_m.abs() < 0.03, "{}", s.to_text());
    }
    assert!((left.final_pose.yaw_rad + right.final_pose.yaw_rad).abs() < 1e-3);
    assert!((left.final_pose.y_m + right.final_pose.y_m).abs() < 1e-3);
    assert!((left.final_pose.x_m - right.final_pose.x_m).abs() < 1e-3);
    // The paper's moment: left gripper pulled, forward and clockwise (measured −1.20 rad),
    // the right one the mirror image.
    let full = |name: &str| {
        let text = Scenario::builtin_text(name).unwrap();
        run_text(&text.replace("[operator]", "[guidance]\none_hand = false\n\n[operator]"))
    };
    let (pl, pr) = (full("pull-left-forward"), full("pull-right-forward"));
    assert!(
        pl.final_pose.x_m > 0.1 && pl.final_pose.yaw_rad < -0.5,
        "{}",
        pl.to_text()
    );
    assert!(
        pr.final_pose.x_m > 0.1 && pr.final_pose.yaw_rad > 0.5,
        "{}",
        pr.to_text()
    );
    assert!((pl.final_pose.yaw_rad + pr.final_pose.yaw_rad).abs() < 1e-3);
}

/// What a sideways pull did: the summary, the lateral and the forward displacement of the
/// body (integrated body-frame velocities), and the lowest forward velocity on the way.
struct Sideways {
    summary: RunSummary,
    lateral_m: f64,
    forward_m: f64,
    min_forward_mps: f64,
    /// The most `|ẏ| − |ẋ|` of the executed motion while driving.
    outside_mps: f64,
}

/// Runs a scenario and checks the ICR zone on every step: `|ẏ| ≤ |ẋ|` for the command and
/// (with a little slack for the wheels' transients) for the actual motion.
fn sideways(text: &str) -> Sideways {
    let scenario = Scenario::from_toml_str(text, None).unwrap();
    let mut runner = Runner::new(&scenario).unwrap();
    let dt = runner.dt_s();
    let (mut lateral_m, mut forward_m, mut min_forward_mps) = (0.0, 0.0, f64::INFINITY);
    let mut outside_mps: f64 = 0.0;
    let summary = runner.run_with(&mut |s: &Snapshot| {
        assert!(
            s.twist_cmd.y_mps.abs() <= s.twist_cmd.x_mps.abs() + 1e-12,
            "command outside the ICR zone at {} s: {:?}",
            s.t_s,
            s.twist_cmd
        );
        // While driving (a reorientation stop moves the wheels between headings, and the
        // body with them), how far the executed motion strays out of the zone (wheel
        // transients); bounded by the callers.
        if s.steering_state == handguide_control::steering::SteeringState::Driving {
            let out = s.body_twist.y_mps.abs() - s.body_twist.x_mps.abs();
            outside_mps = outside_mps.max(out);
        }
        lateral_m += s.body_twist.y_mps * dt;
        forward_m += s.body_twist.x_mps * dt;
        min_forward_mps = min_forward_mps.min(s.body_twist.x_mps);
    });
    Sideways {
        summary,
        lateral_m,
        forward_m,
        min_forward_mps,
        outside_mps,
    }
}

/// Both grippers pulled 10 N left and 5 N forward. With the default estimator (exact on
/// the 4-DOF arm) the robot moves left and forward, never backward. The paper's condition
/// (its virtual spring, Table II) reads the same pull with a backward component: the robot
/// backs off, stops to reorient and hardly moves, still inside the ICR zone; the defect the
/// default removes.
#[test]
fn a_sideways_pull_moves_the_robot_sideways_only_within_the_icr_zone() {
    let text = Scenario::builtin_text("pull-sideways").unwrap();
    let d = sideways(text);
    println!(
        "default: lateral {:.3} m, forward {:.3} m, min forward velocity {:.4} m/s, outside the zone by {:.4} m/s at most",
        d.lateral_m, d.forward_m, d.min_forward_mps, d.outside_mps
    );
    assert!(d.outside_mps <= 0.005, "{}", d.outside_mps);
    assert!(d.lateral_m > 0.2, "{}", d.summary.to_text());
    assert!(d.forward_m > 0.0, "{}", d.summary.to_text());
    assert!(d.min_forward_mps > -0.005, "{}", d.summary.to_text());
    let paper = sideways(&text.replace(
        "estimator_mode = \"exact\"",
        "estimator_mode = \"paper\"\ngain_set = \"paper\"",
    ));
    println!(
        "paper: lateral {:.3} m, forward {:.3} m, min forward velocity {:.4} m/s, outside the zone by {:.4} m/s at most",
        paper.lateral_m, paper.forward_m, paper.min_forward_mps, paper.outside_mps
    );
    // Measured: the default moves 0.442 m left and 0.504 m forward, never backward, within
    // 0.0011 m/s of the zone; the paper's condition hardly moves sideways (0.075 m) and backs
    // off (0.115 m, at up to 0.070 m/s), its executed motion straying up to 0.036 m/s out of
    // the zone while its wheels steer.
    assert!(
        d.lateral_m > 5.0 * paper.lateral_m.abs(),
        "{}",
        paper.summary.to_text()
    );
    assert!(paper.min_forward_mps < -0.01, "{}", paper.summary.to_text());
    assert!(paper.forward_m < 0.0, "{}", paper.summary.to_text());
    assert!(paper.outside_mps < 0.05, "{}", paper.outside_mps);
}

/// Both grippers pulled 6 N forward and 3 N left (27° from the body x axis, inside the ICR
/// zone): once the admittance has risen the robot moves along the pull's direction in its
/// own frame (not clamped) at the speed limit (k_f · |F| = 0.54 m/s > 0.45 m/s), and turns
/// left: the grippers are ahead of the centre, so the sideways part has a moment about it.
#[test]
fn a_diagonal_pull_inside_the_icr_zone_moves_along_it_and_turns_towards_it() {
    let scenario = Scenario::builtin("pull-diagonal").unwrap();
    let robot = handguide_protocol::robot::RobotDescription::irl1();
    let want_deg = 3f64.atan2(6.0).to_degrees();
    let mut runner = Runner::new(&scenario).unwrap();
    let mut held = Vec::new();
    let summary = runner.run_with(&mut |s: &Snapshot| {
        if (3.0..4.5).contains(&s.t_s) {
            held.push(s.body_twist);
        }
    });
    assert!(
        summary.completed && summary.reorientation_stops == 0,
        "{}",
        summary.to_text()
    );
    assert!(!held.is_empty());
    for t in &held {
        let dir_deg = t.y_mps.atan2(t.x_mps).to_degrees();
        assert!(
            (dir_deg - want_deg).abs() < 1.0,
            "{dir_deg}° vs {want_deg}°: {t:?}"
        );
        let v = t.linear_speed_mps();
        assert!(
            (v - robot.limits.max_linear_mps).abs() < 0.01 * robot.limits.max_linear_mps,
            "{t:?}"
        );
        assert!(
            t.yaw_radps > 0.1 && t.yaw_radps < robot.limits.max_angular_radps,
            "{t:?}"
        );
    }
}

/// Both grippers pushed 4 N back, the hands holding their height: straight back at the
/// admittance's step response to `k_f` times the push (`v(t) = k_f F (1 − e^{−t/(M k_f)})`,
/// the gains from the robot description), no yaw, no stop, and still soon after letting go.
/// The same push with bare forces (no grip) buckles the arms about their free shoulder tilt
/// onto the stops: the estimate goes invalid and the robot hardly moves.
#[test]
fn both_grippers_pushed_back_back_the_robot_up_straight_at_the_gain() {
    let robot = handguide_protocol::robot::RobotDescription::irl1();
    let k_f = robot.guidance.k_f_m_per_ns;
    let mass_kg = robot.guidance.admittance.unwrap().mass_kg;
    let push_n = 8.0;
    let text = Scenario::builtin_text("push-both-back").unwrap();
    let scenario = Scenario::from_toml_str(text, None).unwrap();
    let mut runner = Runner::new(&scenario).unwrap();
    let mut worst = 0.0f64;
    let mut last = None;
    let summary = runner.run_with(&mut |s: &Snapshot| {
        assert!(s.body_twist.y_mps.abs() < 1e-3 && s.body_twist.yaw_radps.abs() < 1e-3);
        // From 1.5 s into the push (the base's own acceleration limit and the arms' motion
        // lag the virtual body at first: 6.6 % at 1 s in).
        if (2.0..4.5).contains(&s.t_s) {
            let want = -k_f * push_n * (1.0 - (-(s.t_s - 0.5) / (mass_kg * k_f)).exp());
            worst = worst.max((s.body_twist.x_mps - want).abs() / want.abs());
        }
        last = Some(s.body_twist);
    });
    println!(
        "push back: worst speed error {:.1} % of the gain's",
        100.0 * worst
    );
    assert!(worst < 0.05, "{worst}\n{}", summary.to_text());
    assert_eq!(summary.reorientation_stops, 0);
    assert_eq!(summary.estimator_invalid_count, 0);
    assert!(summary.final_pose.x_m < -0.8, "{}", summary.to_text());
    assert!(last.unwrap().x_mps.abs() < 0.01, "{:?}", last);

    let bare = run_text(&text.replace(
        "grip = { stiffness_n_per_m = 300.0, damping_ns_per_m = 30.0 }\n",
        "",
    ));
    println!("bare push: {}", bare.to_text());
    assert!(bare.estimator_invalid_count > 0, "{}", bare.to_text());
    assert!(bare.final_pose.x_m > -0.5, "{}", bare.to_text());
}

/// A hard one-handed push back (40 N on the left gripper, held at its height) buckles that
/// arm onto its pan and roll stops: one spring is left to read. The guide still moves the
/// robot back, on the springs' saturated reading, instead of refusing every estimate while
/// the person pushes (docs/ESTIMATOR.md, "The saturated reading"); before it, the base
/// hardly moved.
#[test]
fn a_hard_push_that_puts_an_arm_on_two_stops_still_backs_the_robot_up() {
    let text = r#"
name = "push-left-hard"
world = "open"
start_pose = "origin"
duration_s = 3.5

[operator]
kind = "scripted"
grip = { stiffness_n_per_m = 300.0, damping_ns_per_m = 30.0 }

[[operator.segments]]
arm = "left"
start_s = 0.5
end_s = 3.5
force_n = [-40.0, 0.0, 0.0]
frame = "base"
"#;
    let scenario = Scenario::from_toml_str(text, None).unwrap();
    let mut runner = Runner::new(&scenario).unwrap();
    let mut on_both_stops_s = 0.0;
    let summary = runner.run_with(&mut |s: &Snapshot| {
        let q = &s.q_rad[0];
        if q[0] >= 1.19 && q[2] <= -0.79 {
            on_both_stops_s += 1e-3;
        }
    });
    println!(
        "hard push: {:.2} s on pan and roll stops; {}",
        on_both_stops_s,
        summary.to_text()
    );
    assert!(
        on_both_stops_s > 1.0,
        "the push does not buckle the arm: {on_both_stops_s}"
    );
    // Measured: 0.42 m, ending 0.28 m back (turning towards the held side, as a one-handed
    // push back does); refusing the pose, 0.07 m and 0.06 m.
    assert!(summary.path_length_m > 0.3, "{}", summary.to_text());
    assert!(summary.final_pose.x_m < -0.2, "{}", summary.to_text());
    assert_eq!(summary.collisions, 0);
}

fn trace_hash(name: &str, seed: u64, steps: u64) -> u64 {
    let scenario = Scenario::builtin(name).unwrap().with_seed(seed).unwrap();
    let mut runner = Runner::new(&scenario).unwrap();
    let mut h = DefaultHasher::new();
    for _ in 0..steps {
        runner.step();
        let s = runner.snapshot();
        let mut bits: Vec<u64> = vec![s.step];
        let mut f = |v: f64| bits.push(v.to_bits());
        f(s.t_s);
        for v in [s.pose.x_m, s.pose.y_m, s.pose.yaw_rad] {
            f(v);
        }
        for t in [s.body_twist, s.twist_cmd, s.twist_requested] {
            for v in [t.x_mps, t.y_mps, t.yaw_radps] {
                f(v);
            }
        }
        for w in s.wheels {
            for v in [w.steer_rad, w.steer_rate_radps, w.drive_mps] {
                f(v);
            }
        }
        for q in s.q_rad {
            q.iter().for_each(|v| f(*v));
        }
        for i in 0..2 {
            let applied = s.force_world_n[i].unwrap_or_default();
            let base = s.force_base_n[i].unwrap_or_default();
            for v in applied
                .iter()
                .chain(base.iter())
                .chain(s.estimated_force_base_n[i].iter())
            {
                f(*v);
            }
        }
        f(s.footprint_clearance.distance_m);
        f(s.robot_clearance.distance_m);
        bits.hash(&mut h);
        format!("{:?}", s.steering_state).hash(&mut h);
    }
    h.finish()
}

#[test]
fn same_seed_same_trace_bit_for_bit_and_different_seeds_differ() {
    // 8 s: the seed varies the participant's walking speed per path segment, which tells
    // only once the robot has had to lag their pace.
    let a = trace_hash("doorway", 1, 8000);
    let b = trace_hash("doorway", 1, 8000);
    assert_eq!(a, b);
    assert_ne!(a, trace_hash("doorway", 2, 8000));
    assert_eq!(
        trace_hash("doorway-gamepad", 3, 1000),
        trace_hash("doorway-gamepad", 3, 1000)
    );
}

#[test]
fn lost_can_frames_are_lost_on_the_bus_and_the_robot_still_goes() {
    let base = Scenario::builtin_text("pull-both-forward").unwrap();
    let clean = run_text(base);
    let text = format!("{base}\n[[faults]]\nkind = \"can_drop\"\nfraction = 0.05\n");
    let scenario = Scenario::from_toml_str(&text, None).unwrap();
    let mut runner = Runner::new(&scenario).unwrap();
    let s = runner.run();
    let stats = runner.hardware().bus_stats();
    assert!(stats.frames_dropped > 100, "{stats:?}");
    // 5 % of the frames lost: every control loop tolerates it (feedback is 20 ms fresh at
    // 200 Hz, commands are repeated every period), so the pull still moves the robot.
    assert!(
        s.final_pose.x_m > 0.5 * clean.final_pose.x_m,
        "{}\n{}",
        s.to_text(),
        clean.to_text()
    );
}

#[test]
fn a_lost_command_stream_stops_the_base_after_the_watchdog() {
    let base = Scenario::builtin_text("pull-both-forward").unwrap();
    let clean = run_text(base);
    let text = format!("{base}\n[[faults]]\nkind = \"command_loss\"\nstart_s = 1.5\nend_s = 4.5\n");
    let scenario = Scenario::from_toml_str(&text, None).unwrap();
    let mut runner = Runner::new(&scenario).unwrap();
    let lossy = runner.run();
    // The guide publishes at 100 Hz: 300 commands in the 3 s window.
    assert_eq!(lossy.commands_lost, 300);
    assert_eq!(
        runner
            .base_core()
            .counters()
            .get(handguide_protocol::msg::diag::names::WATCHDOG_TRIPS),
        1
    );
    // It stopped within the watchdog's bound after the loss began instead of pulling on
    // to 4.5 s.
    assert!(
        lossy.final_pose.x_m < 0.6 * clean.final_pose.x_m,
        "{}",
        lossy.to_text()
    );
}

#[test]
fn a_failed_arm_encoder_takes_that_arm_out_and_the_other_arm_still_guides() {
    let base = Scenario::builtin_text("pull-both-forward").unwrap();
    let clean = run_text(base);
    let s = run_text(&format!(
        "{base}\n[[faults]]\nkind = \"arm_sensor_fault\"\narm = \"right\"\nstart_s = 1.0\nend_s = 2.0\n"
    ));
    // From 1 s on only the left gripper's pull is read: the robot goes on ahead on it (one
    // hand guiding), and with the paper's full moment it yaws clockwise, away from the held
    // side, where both pulls went straight: the left arm's reading is what moves it.
    assert!(s.final_pose.x_m > 0.1, "{}", s.to_text());
    assert!(clean.final_pose.yaw_rad.abs() < 0.01, "{}", clean.to_text());
    assert!(s.final_pose.yaw_rad.abs() < 0.05, "{}", s.to_text());
    let full = run_text(&format!(
        "{}\n[[faults]]\nkind = \"arm_sensor_fault\"\narm = \"right\"\nstart_s = 1.0\nend_s = 2.0\n",
        base.replace("[operator]", "[guidance]\none_hand = false\n\n[operator]")
    ));
    assert!(full.final_pose.yaw_rad < -0.05, "{}", full.to_text());
}

/// The U-turn at the closed end of the 1.5 m corridor with a guide who turns the robot on
/// the spot where the path doubles back (`spin_above_rad`): they stop at the turning spot,
/// raise the outer gripper over the shoulder, brace the robot with the other hand, push round
/// the pan axis until it faces back, lower the arm and walk out. Measured against the plant
/// (not the person's own account): the robot turned round on the spot (the yaw turned while
/// its centre moved slower than 3 cm/s: 2.31 rad), touched nothing, completed both goals. The
/// same person walking the turn instead turns on the spot by nothing and sweeps the walls
/// closer (chassis 3.3 cm against 8.5 cm; it brushed one while a one-handed forward pull
/// still crabbed the robot with its full lateral force, `ONE_HAND_CRAB_SHARE`).
#[test]
fn a_guide_who_turns_on_the_spot_takes_the_u_turn_without_touching_a_wall() {
    let text = |params: &str| u_turn_text("u-turn", "both", params);
    let spun = run_text(&text("spin_above_rad = 2.5"));
    assert!(spun.completed, "{}", spun.to_text());
    assert_eq!(spun.collisions, 0, "{}", spun.to_text());
    assert!(
        (2.0..3.6).contains(&spun.on_spot_turn_rad),
        "{}",
        spun.to_text()
    );
    assert!(spun.final_pose.yaw_rad.abs() > 2.7, "{}", spun.to_text());
    let walked = run_text(&text(""));
    assert!(walked.completed, "{}", walked.to_text());
    assert!(walked.on_spot_turn_rad < 0.3, "{}", walked.to_text());
    assert!(
        walked.min_clearance_m < spun.min_clearance_m,
        "{}\n{}",
        walked.to_text(),
        spun.to_text()
    );
}

/// A U-turn scenario for the guide holding `hold`, in `world` (a built-in name or a path),
/// with the guide's parameter overrides `params`.
fn u_turn_text(world: &str, hold: &str, params: &str) -> String {
    format!(
        r#"
name = "u-turn-manoeuvre"
description = "U-turn"
seed = 1
world = "{world}"
robot = "irl1"
start_pose = "start"
duration_s = 120.0

[end]
operator_finished = true
in_region = "return_goal"
after_visiting = ["goal"]

[operator]
kind = "guide"
hold = "{hold}"
path = "guide"
params = {{ {params} }}
"#
    )
}

/// Runs `text` and measures on the base plant how far the robot drove backwards (its centre
/// along −x of `{B}`, counted while it backs faster than 2 cm/s).
fn run_measuring_backing(text: &str, base_dir: Option<&std::path::Path>) -> (RunSummary, f64) {
    let scenario = Scenario::from_toml_str(text, base_dir).unwrap();
    let mut runner = Runner::new(&scenario).unwrap();
    let dt = runner.dt_s();
    let mut backed_m = 0.0;
    let s = runner.run_with(&mut |snap| {
        let vx = snap.body_twist.x_mps;
        if vx < -0.02 {
            backed_m -= vx * dt;
        }
    });
    (s, backed_m)
}

/// The U-turn with a guide who makes a three-point turn where the path doubles back
/// (`three_point_above_rad`, the paper's Fig. 6(b)): they stop where the turn begins, drive
/// the robot forward turning until the far wall is near, back it, and walk out once it faces
/// back. Measured on the plant: it drove backwards (0.25 m for this guide), the base stopped
/// to steer its wheels round (2 reorientation stops, the paper's cost of a three-point turn),
/// it turned round and touched nothing; the same guide walking the turn never backs and
/// never stops.
#[test]
fn a_guide_who_makes_a_three_point_turn_backs_the_robot_and_takes_the_u_turn_cleanly() {
    let (turned, backed_m) = run_measuring_backing(
        &u_turn_text("u-turn", "both", "three_point_above_rad = 2.5"),
        None,
    );
    println!(
        "three-point turn: backed {backed_m:.2} m, {} stops, {:.1} s",
        turned.reorientation_stops, turned.duration_s
    );
    assert!(turned.completed, "{}", turned.to_text());
    assert_eq!(turned.collisions, 0, "{}", turned.to_text());
    assert!(backed_m > 0.15, "backed {backed_m} m\n{}", turned.to_text());
    assert!(turned.reorientation_stops >= 1, "{}", turned.to_text());
    assert!(
        turned.final_pose.yaw_rad.abs() > 2.7,
        "{}",
        turned.to_text()
    );
    let (walked, walked_back_m) = run_measuring_backing(&u_turn_text("u-turn", "both", ""), None);
    assert!(walked.completed, "{}", walked.to_text());
    assert!(walked_back_m < 0.02, "walking backed {walked_back_m} m");
    assert_eq!(walked.reorientation_stops, 0, "{}", walked.to_text());
}

/// The paper's doorway, turned round in the room with a three-point turn (its Fig. 6(b))
/// instead of the drawn loop (Fig. 6(a)), by the default guide with both hands. The paper:
/// "with DPI, the fastest performance was recorded with 6(a) instead of the three-point turn
/// path represented by Fig. 6(b). The latter requires more frequent stops to reorient
/// IRL-1's wheels". Measured on the plant: the three-point turn backs the robot, stops it
/// to steer its wheels round, and takes longer; the loop does neither.
#[test]
fn in_the_doorway_a_three_point_turn_is_slower_than_the_loop_and_stops_more() {
    let doorway = Scenario::builtin_text("doorway").unwrap();
    assert!(
        doorway.contains("[operator]\nkind = \"guide\""),
        "{doorway}"
    );
    let turned_text = doorway.replace(
        "[operator]\nkind = \"guide\"",
        "[operator]\nkind = \"guide\"\nparams = { three_point_above_rad = 1.65 }",
    );
    let (looped, looped_back_m) = run_measuring_backing(doorway, None);
    let (turned, backed_m) = run_measuring_backing(&turned_text, None);
    println!(
        "doorway: loop {:.1} s, {} stops; three-point turn {:.1} s, {} stops, backed {backed_m:.2} m",
        looped.duration_s,
        looped.reorientation_stops,
        turned.duration_s,
        turned.reorientation_stops
    );
    assert_doorway_done(&looped);
    assert_doorway_done(&turned);
    assert_eq!(turned.collisions, 0, "{}", turned.to_text());
    assert!(backed_m > 0.1, "backed {backed_m} m");
    assert!(looped_back_m < 0.02, "the loop backed {looped_back_m} m");
    assert!(
        turned.reorientation_stops > looped.reorientation_stops,
        "{}\n{}",
        turned.to_text(),
        looped.to_text()
    );
    assert!(
        turned.duration_s > looped.duration_s + 3.0,
        "{}\n{}",
        turned.to_text(),
        looped.to_text()
    );
}

/// The three-point turn was tuned on the U-turn; tried on a world it was not (a 1.8 m
/// dead-end corridor written for this test, turned in with a semicircle of 0.45 m), with
/// each way of holding the robot: the robot backs, turns round and comes out without
/// touching a wall, with one hand more slowly (more legs, more stops).
#[test]
fn a_three_point_turn_works_in_a_dead_end_it_was_not_tuned_on() {
    let dir = std::env::temp_dir().join(format!("handguide-dead-end-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (w, c, r, cx) = (1.8, 0.9, 0.45, 3.9);
    let mut waypoints = vec![(0.3, c), (2.3, c - r), (cx, c - r)];
    for k in 1..12 {
        let a = -std::f64::consts::FRAC_PI_2 + f64::from(k) * std::f64::consts::PI / 12.0;
        waypoints.push((cx + r * a.cos(), c + r * a.sin()));
    }
    waypoints.extend([(cx, c + r), (2.3, c + r), (0.3, c)]);
    let waypoints: Vec<String> = waypoints
        .iter()
        .map(|(x, y)| format!("[{x:.3}, {y:.3}]"))
        .collect();
    let world = format!(
        r#"
name = "dead-end-1.8"
description = "A 1.8 m corridor closed at the far end."

[[walls]]
name = "south"
from_m = [-0.5, 0.0]
to_m = [5.0, 0.0]

[[walls]]
name = "north"
from_m = [-0.5, {w}]
to_m = [5.0, {w}]

[[walls]]
name = "end"
from_m = [5.0, 0.0]
to_m = [5.0, {w}]

[[walls]]
name = "behind"
from_m = [-0.5, 0.0]
to_m = [-0.5, {w}]

[poses.start]
x_m = 0.3
y_m = {c}
yaw_rad = 0.0

[regions.goal]
kind = "circle"
center_m = [{cx}, {goal_y}]
radius_m = 0.4

[regions.return_goal]
kind = "box"
min_m = [-0.2, {lo}]
max_m = [0.8, {hi}]

[paths.guide]
waypoints_m = [{points}]
"#,
        goal_y = c - r + 0.1,
        lo = c - 0.4,
        hi = c + 0.4,
        points = waypoints.join(", ")
    );
    std::fs::write(dir.join("dead-end.toml"), world).unwrap();
    let mut stops = Vec::new();
    for hold in ["both", "left", "right"] {
        let (s, backed_m) = run_measuring_backing(
            &u_turn_text("dead-end.toml", hold, "three_point_above_rad = 2.5"),
            Some(&dir),
        );
        assert!(s.completed, "{hold}: {}", s.to_text());
        assert_eq!(s.collisions, 0, "{hold}: {}", s.to_text());
        assert!(
            backed_m > 0.1,
            "{hold}: backed {backed_m} m\n{}",
            s.to_text()
        );
        assert!(s.final_pose.yaw_rad.abs() > 2.7, "{hold}: {}", s.to_text());
        stops.push(s.reorientation_stops);
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(stops[1] > stops[0] && stops[2] > stops[0], "{stops:?}");
}

/// The simulated bus during the doorway walk carries what the protocol's schedule says the
/// deployed rates put on it: the arm's joints exchanged at 200 Hz (every fifth 1 kHz tick),
/// a command to each wheel once per 100 Hz base step and their feedback at the modules'
/// 200 Hz, heartbeats from the 12 emulated modules and the 2 hosts, gains at 10 Hz. The schedule counts every frame fully stuffed, the bus the
/// stuff bits the payloads need, so the measured load lies under the worst case and not far
/// under it; and both under the 70 % ceiling.
#[test]
fn the_doorway_loads_the_bus_as_the_schedule_of_the_deployed_rates_says() {
    use handguide_protocol::can::schedule::{MAX_LOAD_FRACTION, Schedule, ScheduleConfig};
    let scenario = Scenario::builtin("doorway").unwrap();
    let mut runner = Runner::new(&scenario).unwrap();
    // Past the start-up (modules reset and started, first exchanges), then a 2 s window.
    let bits_at = |r: &mut Runner, until_ns: u64| {
        while r.now_ns() < until_ns {
            assert!(r.step(), "the walk ended before {until_ns} ns");
        }
        let s = r.hardware().bus_stats();
        (s.now_ns, s.busy_ns, s.frames)
    };
    let (t0, busy0, frames0) = bits_at(&mut runner, 3_000_000_000);
    let (t1, busy1, frames1) = bits_at(&mut runner, 5_000_000_000);
    let seconds = (t1 - t0) as f64 * 1e-9;
    let measured = (busy1 - busy0) as f64 / (t1 - t0) as f64;
    let frames_per_s = (frames1 - frames0) as f64 / seconds;
    let desc = handguide_protocol::robot::RobotDescription::irl1();
    let deployed = Schedule::new(&ScheduleConfig {
        wheel_command_rate_hz: 100.0,
        heartbeat_senders: 12 + 2,
        ..ScheduleConfig::for_robot(&desc, 200.0)
    });
    let analytic = deployed.load_fraction();
    println!(
        "doorway, 3-5 s: {frames_per_s:.0} frames/s (schedule {:.0}), measured load {:.2} %, \
         schedule worst case {:.2} %",
        deployed.frames_per_s(),
        measured * 100.0,
        analytic * 100.0
    );
    assert_eq!(frames_per_s.round(), deployed.frames_per_s().round());
    assert!(measured <= analytic, "{measured} > {analytic}");
    assert!(measured >= 0.8 * analytic, "{measured} vs {analytic}");
    assert!(analytic <= MAX_LOAD_FRACTION);
}

/// The default guide walking `world`'s guide path to its goal holding only the `hold`
/// gripper (120 s at most).
fn corner_walk(world: &str, hold: &str) -> String {
    format!(
        r#"
name = "corner-{hold}-hand"
description = "{world}, {hold} gripper only"
seed = 1
world = "{world}"
robot = "irl1"
start_pose = "start"
duration_s = 120.0

[end]
operator_finished = true
in_region = "goal"

[operator]
kind = "guide"
hold = "{hold}"
path = "guide"
"#
    )
}

/// A guide holding only the left gripper turns the robot left round the L corridor's corner:
/// they pull that gripper back and inward, which rolls the upper arm onto its −0.8 rad stop
/// for seconds. The estimator reads the force past the stop (docs/ESTIMATOR.md, "Reading
/// past a stiff joint on its stop"); when it refused such a pose the wrench was zero while
/// the person pulled at their force limit, and the robot stood at the corner until the
/// time ran out (120 s; 10,916 estimates refused, about every guide step from the corner on).
#[test]
fn a_one_handed_guide_who_rolls_the_held_arm_onto_its_stop_still_walks_the_robot_round_the_corner()
{
    let text = corner_walk("l-corridor", "left");
    let scenario = Scenario::from_toml_str(&text, None).unwrap();
    let mut runner = Runner::new(&scenario).unwrap();
    let (mut on_stop_s, dt_s) = (0.0, runner.dt_s());
    let s = runner.run_with(&mut |snap| {
        if snap.q_rad[0][2] <= -0.8 + 0.01 {
            on_stop_s += dt_s;
        }
    });
    assert!(on_stop_s > 1.0, "roll on its stop for {on_stop_s} s");
    assert!(s.completed, "{}", s.to_text());
    assert!(s.duration_s < 40.0, "{}", s.to_text());
    // The estimate was refused for a few steps at most (the roll's passage onto the stop).
    assert!(s.estimator_invalid_count < 200, "{}", s.to_text());
    // Without touching the corner: the backward pull on the inside gripper keeps its moment
    // and turns the robot towards it (docs/DESIGN.md §4.7). When one-handed guiding took
    // that share out as it does a forward pull's, the robot backed off the corner barely
    // turning and then swung forward into it (1 contact, 1.2 s, clearance 0).
    assert_eq!(s.collisions, 0, "{}", s.to_text());
    assert!(s.min_clearance_with_arms_m > 0.02, "{}", s.to_text());
}

/// The L corridor mirrored into a right turn, the guide holding only the right gripper: the
/// same inside turn on the other side (a world that is not shipped, as a new user would
/// write it). Before the backward pull kept its moment, 8 sampled right-handed
/// participants touched its inner corner 7 times in 8 trials (and 15 left-handed ones the
/// shipped corner 16 times in 15).
#[test]
fn a_one_handed_guide_turns_the_robot_towards_the_held_side_round_a_mirrored_corner() {
    let dir = std::env::temp_dir().join(format!("handguide-l-right-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("l-right.toml"),
        r#"
name = "l-right"
description = "1.2 m corridor, 90 degree right turn (the L corridor mirrored)."

[[walls]]
name = "north"
from_m = [-0.5, 0.0]
to_m = [4.8, 0.0]

[[walls]]
name = "east"
from_m = [4.8, 0.0]
to_m = [4.8, -5.0]

[[walls]]
name = "inner_south"
from_m = [-0.5, -1.2]
to_m = [3.6, -1.2]

[[walls]]
name = "inner_west"
from_m = [3.6, -1.2]
to_m = [3.6, -5.0]

[[walls]]
name = "west_cap"
from_m = [-0.5, 0.0]
to_m = [-0.5, -1.2]

[[walls]]
name = "south_cap"
from_m = [3.6, -5.0]
to_m = [4.8, -5.0]

[poses.start]
x_m = 0.3
y_m = -0.6
yaw_rad = 0.0

[regions.goal]
kind = "box"
min_m = [3.7, -4.6]
max_m = [4.7, -3.6]

[paths.guide]
waypoints_m = [[0.3, -0.6], [4.2, -0.6], [4.2, -4.3]]
"#,
    )
    .unwrap();
    let text = corner_walk("l-right.toml", "right");
    let scenario = Scenario::from_toml_str(&text, Some(&dir)).unwrap();
    let s = Runner::new(&scenario).unwrap().run();
    std::fs::remove_dir_all(&dir).ok();
    assert!(s.completed, "{}", s.to_text());
    assert!(s.duration_s < 40.0, "{}", s.to_text());
    assert_eq!(s.collisions, 0, "{}", s.to_text());
    // Round the corner: facing down the second leg.
    assert!(
        (s.final_pose.yaw_rad + std::f64::consts::FRAC_PI_2).abs() < 0.4,
        "{}",
        s.to_text()
    );
}

/// Second differences of a joint trajectory over 12 ms (a quarter period at 20 Hz), RMS over
/// each second, the worst second: radians. Slow guiding gives a few milliradians; an arm
/// ringing in the hand gives tenths.
fn worst_ringing_rad(q: &[[f64; 4]]) -> f64 {
    const H: usize = 12;
    let mut worst: f64 = 0.0;
    for second in q.chunks(1000) {
        if second.len() <= 2 * H {
            continue;
        }
        let sum: f64 = (H..second.len() - H)
            .map(|i| {
                (0..4)
                    .map(|j| (second[i + H][j] - 2.0 * second[i][j] + second[i - H][j]).powi(2))
                    .sum::<f64>()
            })
            .sum();
        worst = worst.max((sum / second.len() as f64).sqrt());
    }
    worst
}

/// Found in the doorway: with the spring and damper closed on the host, on feedback
/// exchanged at 200 Hz, 3 of 30 sampled participants (seeds 1, 3 and 22; all slowing through
/// the door) set the left arm ringing at about 20 Hz in their hand at the room's loop, for
/// 3–4 s (worst second 0.42–0.56 rad of second difference; yaw jerk 15.9–18.0 rad/s³);
/// closed in the joint modules, at their own rate on their own measurements (the default),
/// none of the 30 does (worst second 0.003 rad, yaw jerk 4.5–4.8 rad/s³ for those three).
/// Docs: NODES.md, "Where the impedance loop is closed".
#[test]
fn the_joint_modules_closing_the_impedance_loop_keep_a_held_arm_from_ringing() {
    use handguide_cores::arm::{ArmCoreConfig, ImpedanceLoop};
    use handguide_sim::runner::StackConfig;

    let text = Scenario::builtin_text("doorway").unwrap().replace(
        "path = \"guide\"\n",
        "path = \"guide\"\nsample_params = true\n",
    );
    let run_with = |seed, impedance_loop| {
        let scenario = Scenario::from_toml_str(&text, None)
            .unwrap()
            .with_seed(seed)
            .unwrap();
        let config = StackConfig {
            arm: ArmCoreConfig {
                impedance_loop,
                ..ArmCoreConfig::default()
            },
            ..StackConfig::default()
        };
        let mut left = Vec::new();
        let summary =
            Runner::with_config(&scenario, &config)
                .unwrap()
                .run_with(&mut |s: &Snapshot| {
                    left.push(std::array::from_fn(|j| s.q_rad[0][j]));
                });
        (summary, worst_ringing_rad(&left))
    };
    for seed in [1, 3, 22] {
        let (modules, calm) = run_with(seed, ImpedanceLoop::Modules);
        assert_doorway_done(&modules);
        assert!(
            calm < 0.02,
            "seed {seed}: {calm} rad\n{}",
            modules.to_text()
        );
        assert!(
            modules.yaw_jerk_rms_radps3 < SMOOTH_YAW_JERK_RADPS3,
            "seed {seed}\n{}",
            modules.to_text()
        );
        let (host, ringing) = run_with(seed, ImpedanceLoop::Host);
        assert!(
            ringing > 0.2,
            "seed {seed}: {ringing} rad\n{}",
            host.to_text()
        );
        assert!(
            host.yaw_jerk_rms_radps3 > SMOOTH_YAW_JERK_RADPS3,
            "seed {seed}"
        );
    }
}

/// Issue 12's "slows down at a door": a sampled participant (who walks no faster than
/// 0.25–0.35 m/s where the free width across their path is under 1.1 m, slowing over the
/// metre before it) takes the 75 cm door without dragging the robot through it: the robot
/// is at its 0.45 m/s limit there, pulled at about 20 N by the same person told not to slow
/// down; slowing, they pull less and the robot slows with them, and nothing is touched.
/// Measured (release, seed 1): mean pull within 0.3 m of the door line 13.8 vs 19.9 N, the
/// least speed within 0.5 m of it 0.374 vs 0.448 m/s; 27.2 vs 26.4 s for the whole walk.
#[test]
fn a_person_slows_down_through_the_door_and_the_robot_with_them() {
    let text = Scenario::builtin_text("doorway")
        .unwrap()
        .replace("world = \"doorway\"", "world = \"door-75\"")
        .replace(
            "path = \"guide\"\n",
            "path = \"guide\"\nsample_params = true\n",
        );
    let in_the_door = |text: &str| {
        let scenario = Scenario::from_toml_str(text, None).unwrap();
        let (mut pulls, mut least) = (Vec::new(), f64::INFINITY);
        let summary = Runner::new(&scenario)
            .unwrap()
            .run_with(&mut |s: &Snapshot| {
                let off_door_m = (s.pose.y_m - 2.05).abs();
                if off_door_m < 0.3 {
                    pulls.push(
                        s.force_world_n
                            .iter()
                            .flatten()
                            .map(|f| f.norm())
                            .sum::<f64>(),
                    );
                }
                if off_door_m < 0.5 {
                    least = least.min(s.body_twist.linear_speed_mps());
                }
            });
        assert_doorway_done(&summary);
        let mean_pull = pulls.iter().sum::<f64>() / pulls.len() as f64;
        (summary, mean_pull, least)
    };
    let (slowing, pull, least) = in_the_door(&text);
    let (striding, striding_pull, striding_least) = in_the_door(&format!(
        "{text}\n[operator.params]\npassage_width_m = 0.0\n"
    ));
    assert!(pull < 0.8 * striding_pull, "{pull} vs {striding_pull} N");
    assert!(
        least < 0.9 * striding_least,
        "{least} vs {striding_least} m/s"
    );
    assert_eq!(slowing.collisions, 0, "{}", slowing.to_text());
    assert!(
        slowing.duration_s < striding.duration_s + 2.0,
        "{} vs {} s",
        slowing.duration_s,
        striding.duration_s
    );
}

/// The advice on bare scripted forces (`Scenario::advice`) against the simulated arm: seeded
/// random forces on one gripper, no grip, in every direction. Where the advice says the
/// free shoulder tilt will rest on a stop, the simulated arm ends the push on it; where it
/// says nothing, the arm ends off its stops, near the tilt its statics predict. Forces whose predicted swing ends within
/// 0.2 rad of a stop are left out (the other joints give under load, and the estimate of
/// the target is the rigid arm's).
#[test]
fn the_advice_on_bare_forces_says_which_rest_an_arm_on_its_tilt_stop() {
    use handguide_control::kinematics::ArmModel;
    use handguide_protocol::robot::{ArmSide, JointRole, RobotDescription};
    use handguide_sim::scenario::advice::tilt_swing;
    use nalgebra::Vector3;
    use rand::{Rng, SeedableRng};

    let robot = RobotDescription::irl1();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(13);
    let (mut advised, mut quiet) = (0, 0);
    let mut tried = 0;
    while advised + quiet < 10 && tried < 100 {
        tried += 1;
        let side = if rng.random_bool(0.5) {
            ArmSide::Left
        } else {
            ArmSide::Right
        };
        // Uniform on the sphere, 4 to 10 N.
        let z: f64 = rng.random_range(-1.0..1.0);
        let phi: f64 = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        let r = (1.0 - z * z).sqrt();
        let f = Vector3::new(r * phi.cos(), r * phi.sin(), z) * rng.random_range(4.0..10.0);
        let model = ArmModel::new(robot.arms.get(side), robot.gravity_mps2).unwrap();
        let tilt = model.joint_index(JointRole::Tilt).unwrap();
        let limits = model.joints()[tilt].limits;
        let home = handguide_sim::scenario::DEFAULT_ARM_HOME_RAD;
        let swing = tilt_swing(&model, &home, &f).unwrap();
        let margin = (swing.to_rad - limits.min_rad)
            .abs()
            .min((swing.to_rad - limits.max_rad).abs());
        if margin < 0.2 || swing.in_plane_n < 1.0 {
            continue;
        }
        let text = format!(
            r#"
name = "bare-force"
world = "open"
start_pose = "origin"
duration_s = 3.0

[operator]
kind = "scripted"

[[operator.segments]]
arm = "{side}"
start_s = 0.2
end_s = 3.0
force_n = [{}, {}, {}]
frame = "base"
"#,
            f.x, f.y, f.z
        );
        let scenario = Scenario::from_toml_str(&text, None).unwrap();
        let advice = scenario.advice();
        let arm = match side {
            ArmSide::Left => 0,
            ArmSide::Right => 1,
        };
        let mut runner = Runner::new(&scenario).unwrap();
        let mut end_tilt = f64::NAN;
        runner.run_with(&mut |s: &Snapshot| end_tilt = s.q_rad[arm][tilt]);
        let on_stop =
            (end_tilt - limits.min_rad).abs() < 0.05 || (end_tilt - limits.max_rad).abs() < 0.05;
        println!(
            "{side} {:.1} N ({:.2}, {:.2}, {:.2}): swing to {:.2}, ended at {end_tilt:.2}; \
             advice: {}",
            f.norm(),
            f.x,
            f.y,
            f.z,
            swing.to_rad,
            advice.len()
        );
        assert_eq!(
            !advice.is_empty(),
            on_stop,
            "{side} {f:?}: swing {swing:?}, ended at {end_tilt}, advice {advice:?}"
        );
        if on_stop {
            advised += 1;
        } else {
            // Off the stops, near where the statics put it (measured: within 0.2 rad; the
            // base moves under the arm and the push is 2.8 s long).
            assert!(
                (end_tilt - swing.to_rad).abs() < 0.3,
                "{f:?}: {swing:?}, {end_tilt}"
            );
            quiet += 1;
        }
    }
    assert!(advised >= 3 && quiet >= 3, "{advised} advised, {quiet} not");
}

use std::f64::consts::FRAC_PI_2;

use approx::assert_abs_diff_eq;
use handguide_control::guidance::Twist2;
use handguide_control::steering::Pose2;
use handguide_protocol::robot::{ArmSide, VelocityLimits};
use nalgebra::{Point2, Vector2, Vector3};
use proptest::prelude::*;

use super::*;
use crate::world::World;

const LIMITS: VelocityLimits = VelocityLimits {
    max_linear_mps: 0.45,
    max_angular_radps: 0.50,
};

fn doorway_path() -> Vec<Point2<f64>> {
    World::doorway()
        .path("guide")
        .expect("doorway guide path")
        .points()
        .collect()
}

fn start_pose() -> Pose2 {
    World::doorway().pose("start").expect("start pose")
}

/// Grippers at home in `{B}`: 0.45 m ahead, 0.25 m either side, 0.95 m up.
const HOME: [Vector3<f64>; 2] = [
    Vector3::new(0.45, 0.25, 0.95),
    Vector3::new(0.45, -0.25, 0.95),
];

fn world_point(pose: &Pose2, p: Vector3<f64>) -> Vector3<f64> {
    let w = pose.world_from_body(Point2::new(p.x, p.y));
    Vector3::new(w.x, w.y, p.z)
}

fn grippers_at(pose: &Pose2) -> [Vector3<f64>; 2] {
    [world_point(pose, HOME[0]), world_point(pose, HOME[1])]
}

// ----- path ------------------------------------------------------------------------------------

#[test]
fn path_track_points_and_local_projection() {
    let path = PathTrack::new(doorway_path()).expect("valid");
    assert_abs_diff_eq!(path.point_at(0.5), Point2::new(0.0, 1.5), epsilon = 1e-12);
    assert_abs_diff_eq!(path.point_at(-1.0), Point2::new(0.0, 1.0), epsilon = 1e-12);
    assert_abs_diff_eq!(path.point_at(1e3), Point2::new(0.0, 1.0), epsilon = 1e-12);
    // The path folds back on itself: the same point projects onto the way in or the way out
    // depending on where the window is.
    let p = Point2::new(0.05, 1.5);
    let (s_in, d_in) = path.project_within(p, 0.0, 1.0);
    assert_abs_diff_eq!(s_in, 0.5, epsilon = 1e-12);
    assert_abs_diff_eq!(d_in, 0.05, epsilon = 1e-12);
    let l = path.length_m();
    let (s_out, _) = path.project_within(p, l - 1.0, l);
    assert_abs_diff_eq!(s_out, l - 0.5, epsilon = 1e-12);
    assert!(PathTrack::new(vec![Point2::new(1.0, 1.0), Point2::new(1.0, 1.0)]).is_err());
    match PathTrack::new(vec![Point2::new(0.0, 0.0), Point2::new(f64::NAN, 1.0)]) {
        Err(PeopleError::Invalid { field, .. }) => assert_eq!(field, "path[1]"),
        other => panic!("{other:?}"),
    }
}

/// Hairpins are where the path doubles back within the window, measured against the turn
/// drawn: the U-turn world's semicircle (π, at its apex), none in the doorway's loop at the
/// shown threshold, none on a straight or L-shaped path, none for a window or angle that is
/// not positive.
#[test]
fn hairpins_are_found_where_the_path_doubles_back() {
    let uturn = World::shipped("u-turn").expect("u-turn");
    let path = PathTrack::new(uturn.path("guide").expect("guide").points().collect()).expect("ok");
    let h = path.hairpins(HAIRPIN_WINDOW_M, GuideParams::SHOWN_SPIN_ABOVE_RAD);
    assert_eq!(h.len(), 1, "{h:?}");
    assert_abs_diff_eq!(h[0].turn_rad, std::f64::consts::PI, epsilon = 0.1);
    // The apex is the semicircle's far point (4.25, 0.75), the exit on the way back.
    let apex = path.point_at(h[0].apex_m);
    assert!((apex - Point2::new(4.25, 0.75)).norm() < 0.05, "{apex}");
    let exit = path.point_at(h[0].exit_m);
    assert!(exit.x < 3.95 && (exit.y - 1.1).abs() < 0.02, "{exit}");
    let doorway = PathTrack::new(doorway_path()).expect("ok");
    assert!(
        doorway
            .hairpins(HAIRPIN_WINDOW_M, GuideParams::SHOWN_SPIN_ABOVE_RAD)
            .is_empty()
    );
    let l = PathTrack::new(vec![
        Point2::new(0.0, 0.0),
        Point2::new(3.0, 0.0),
        Point2::new(3.0, 3.0),
    ])
    .expect("ok");
    assert!(l.hairpins(1.5, 2.0).is_empty());
    // The same corner is a hairpin for a threshold below a quarter turn, turning left.
    let corner = l.hairpins(1.5, 1.2);
    assert_eq!(corner.len(), 1);
    assert_abs_diff_eq!(corner[0].turn_rad, FRAC_PI_2, epsilon = 1e-6);
    assert_abs_diff_eq!(corner[0].apex_m, 3.0, epsilon = 0.15);
    for (w, a) in [
        (0.0, 1.0),
        (1.5, 0.0),
        (f64::NAN, 1.0),
        (1.5, f64::INFINITY),
    ] {
        assert!(path.hairpins(w, a).is_empty(), "{w} {a}");
    }
}

/// The three-point turner's threshold finds the U-turn's end and the doorway's loop (and
/// the doors', the same path), not the L corridor's right angle or anything in the clutter.
#[test]
fn three_point_turns_are_made_at_the_u_turn_and_the_rooms_loop_not_at_a_corner() {
    for (name, expected) in [
        ("u-turn", 1),
        ("doorway", 1),
        ("door-75", 1),
        ("door-80", 1),
        ("door-100", 1),
        ("l-corridor", 0),
        ("clutter", 0),
    ] {
        let w = World::shipped(name).expect("shipped");
        let path = PathTrack::new(w.path("guide").expect("guide").points().collect()).expect("ok");
        let h = path.hairpins(HAIRPIN_WINDOW_M, GuideParams::THREE_POINT_ABOVE_RAD);
        assert_eq!(h.len(), expected, "{name}: {h:?}");
    }
}

#[test]
fn spin_parameters_are_validated() {
    for (field, bad) in [
        ("spin_above_rad", -0.1),
        ("spin_above_rad", 4.0),
        ("spin_push_m", 0.0),
        ("spin_push_m", f64::NAN),
    ] {
        let mut p = GuideParams::default();
        match field {
            "spin_above_rad" => p.spin_above_rad = bad,
            _ => p.spin_push_m = bad,
        }
        match p.validate() {
            Err(PeopleError::Invalid { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{field} = {bad}: {other:?}"),
        }
    }
}

/// The three-point turn's threshold is an angle like the spin's, and a person chooses one
/// manoeuvre at a hairpin: both set is refused, the error naming both values.
#[test]
fn three_point_parameters_are_validated_and_exclude_the_spin() {
    for bad in [-0.1, 4.0, f64::NAN] {
        let p = GuideParams {
            three_point_above_rad: bad,
            ..GuideParams::default()
        };
        match p.validate() {
            Err(PeopleError::Invalid { field, .. }) => assert_eq!(field, "three_point_above_rad"),
            other => panic!("{bad}: {other:?}"),
        }
    }
    let both = GuideParams {
        three_point_above_rad: 2.5,
        spin_above_rad: 2.0,
        ..GuideParams::default()
    };
    match both.validate() {
        Err(PeopleError::Invalid { field, reason }) => {
            assert_eq!(field, "three_point_above_rad");
            assert!(
                reason.contains("2.5") && reason.contains("spin_above_rad 2"),
                "{reason}"
            );
        }
        other => panic!("{other:?}"),
    }
    let one = GuideParams {
        three_point_above_rad: 2.5,
        ..GuideParams::default()
    };
    assert!(one.validate().is_ok());
}

/// A guide who makes three-point turns walks to where the hairpin's window begins, not to
/// its apex, and stops there while the robot stands behind them; a guide who spins walks on
/// to the apex. Measured on the U-turn's path with a robot that stays where it is put.
#[test]
fn a_three_point_turn_starts_where_the_hairpin_begins() {
    let uturn = World::shipped("u-turn").expect("u-turn");
    let points: Vec<Point2<f64>> = uturn.path("guide").expect("guide").points().collect();
    let track = PathTrack::new(points.clone()).expect("ok");
    let h = track.hairpins(HAIRPIN_WINDOW_M, GuideParams::SHOWN_SPIN_ABOVE_RAD)[0];
    let stop_at = |params: GuideParams| {
        let mut g = Guide::new(params, points.clone(), Hold::Both, 1).expect("valid");
        // The robot is carried along the path up to where the person is, at most 0.4 m/s,
        // like one that follows their pull.
        let dt = 0.01;
        let mut s_robot = 0.0;
        for k in 0..4000 {
            let t = f64::from(k) * dt;
            let p = track.point_at(s_robot);
            let yaw = track.chord_heading(s_robot, 0.3);
            let pose = Pose2::new(p.x, p.y, yaw);
            let grip = |side: f64| {
                let w = pose.world_from_body(Point2::new(0.45, 0.25 * side));
                Vector3::new(w.x, w.y, 1.0)
            };
            g.step(t, dt, &pose, [grip(1.0), grip(-1.0)], [Vector3::zeros(); 2]);
            if g.turning_three_point() || g.spinning() {
                return (g.progress() * track.length_m(), true);
            }
            let s_person = g.progress() * track.length_m();
            s_robot = (s_robot + 0.4 * dt).min(s_person.max(s_robot));
        }
        (g.progress() * track.length_m(), false)
    };
    let (s3, started3) = stop_at(GuideParams {
        three_point_above_rad: GuideParams::SHOWN_SPIN_ABOVE_RAD,
        ..GuideParams::default()
    });
    assert!(started3, "the three-point turn began");
    assert_abs_diff_eq!(s3, h.apex_m - 0.5 * HAIRPIN_WINDOW_M, epsilon = 1e-3);
    let (s_spin, started_spin) = stop_at(GuideParams {
        spin_above_rad: GuideParams::SHOWN_SPIN_ABOVE_RAD,
        ..GuideParams::default()
    });
    assert!(started_spin, "the spin began");
    assert_abs_diff_eq!(s_spin, h.apex_m, epsilon = 1e-3);
}

// ----- guide -----------------------------------------------------------------------------------

#[test]
fn sampled_participants_are_reproducible_and_valid() {
    assert_eq!(GuideParams::sample(42), GuideParams::sample(42));
    assert_ne!(GuideParams::sample(42), GuideParams::sample(43));
    assert_eq!(GamepadParams::sample(42), GamepadParams::sample(42));
    for seed in 0..200 {
        let g = GuideParams::sample(seed);
        g.validate().expect("sampled guide is valid");
        assert!(g.walking_speed_mps <= 1.0);
        GamepadParams::sample(seed)
            .validate()
            .expect("sampled operator is valid");
    }
    GuideParams::default().validate().expect("default is valid");
    let bad = GuideParams {
        walking_speed_mps: 1.5,
        ..GuideParams::default()
    };
    match bad.validate() {
        Err(PeopleError::Invalid { field, .. }) => assert_eq!(field, "walking_speed_mps"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn guide_pulls_comfortably_then_harder_and_waits_for_a_robot_that_does_not_move() {
    let params = GuideParams::default();
    let mut guide = Guide::new(params, doorway_path(), Hold::Both, 1).expect("valid");
    let pose = start_pose();
    let grippers = grippers_at(&pose);
    let dt = 0.01;
    let mut progress = Vec::new();
    for k in 0..600 {
        let t = k as f64 * dt;
        let f = guide.step(t, dt, &pose, grippers, [Vector3::zeros(); 2]);
        progress.push(guide.progress());
        if k % 5 == 0 && k < 110 {
            eprintln!("{t:.2} {:.2}", f[0].unwrap().norm());
        }
        for fi in f.iter().map(|f| f.expect("both held")) {
            // Along the path (+y in the world) only.
            assert!(fi.x.abs() < 1e-9 && fi.y >= 0.0, "{fi:?}");
            if t < params.patience_s {
                // Patient: the comfortable pull, settled by 0.8 s (overshot at first by the
                // damping of the person's arm while their hand moves on ahead).
                assert!(
                    fi.norm() <= 2.0 * params.comfortable_pull_n,
                    "{t} s: {fi:?}"
                );
                if t > 0.8 {
                    assert!(
                        (fi.norm() - params.comfortable_pull_n).abs() < 1.0,
                        "{t} s: {fi:?}"
                    );
                }
            }
            if t > params.patience_s + params.effort_time_s + 1.5 {
                // Then as hard as they will.
                assert_abs_diff_eq!(fi.norm(), params.max_force_n, epsilon = 0.5);
            }
        }
        if (0.6..params.patience_s).contains(&t) {
            assert!(guide.effort() == 0.0);
        }
    }
    assert!(guide.effort() == 1.0);
    // Standing still, within a millimetre (the lead settling on the force limit).
    let length_m = PathTrack::new(doorway_path()).expect("ok").length_m();
    assert!(
        (progress[599] - progress[500]) * length_m < 1e-3,
        "the person stopped advancing"
    );
    assert!(guide.lead_now_m() <= params.lead_m);
    assert!(!guide.finished());
    assert!(guide.peak_force_n() <= params.max_force_n);
}

/// The default participant walking at one speed (no jitter).
fn steady_walker() -> GuideParams {
    GuideParams {
        speed_jitter: 0.0,
        ..GuideParams::default()
    }
}

/// A straight 30 m path along +x and a kinematic robot that goes where the summed pull says:
/// `v → min(k_f F_x, cap_mps)` along x with a 0.5 s lag (an admittance), grippers rigidly at
/// home. Returns, per step, the time, the larger pull along x and the robot's speed.
fn straight_follower(params: GuideParams, cap_mps: f64, seconds: f64) -> Vec<(f64, f64, f64)> {
    let path = vec![Point2::new(0.0, 0.0), Point2::new(30.0, 0.0)];
    let guide = Guide::new(params, path, Hold::Both, 1).expect("valid");
    let pulls = follower_with(guide, cap_mps, seconds);
    pulls
        .into_iter()
        .map(|(t, _, v, pull)| (t, pull, v))
        .collect()
}

/// [`straight_follower`] with a guide already built (on the straight path along +x):
/// per step the time, the robot's x, its speed and the larger pull along x.
fn follower_with(mut guide: Guide, cap_mps: f64, seconds: f64) -> Vec<(f64, f64, f64, f64)> {
    let params = *guide.params();
    let (k_f, tau_s) = (0.04, 0.5);
    let mut pose = Pose2::new(0.0, 0.0, 0.0);
    let mut v = 0.0;
    let dt = 0.01;
    let mut out = Vec::new();
    let mut t = 0.0;
    while t < seconds {
        let vel = Vector3::new(v, 0.0, 0.0);
        let f = guide.step(t, dt, &pose, grippers_at(&pose), [vel; 2]);
        let f = f.map(|f| f.expect("held"));
        v += ((k_f * (f[0].x + f[1].x)).clamp(0.0, cap_mps) - v) * (dt / tau_s);
        pose = Pose2::new(pose.x_m + v * dt, 0.0, 0.0);
        out.push((t, pose.x_m, v, f[0].x.max(f[1].x)));
        assert!((0.0..=params.lead_m).contains(&guide.lead_now_m()));
        t += dt;
    }
    out
}

#[test]
fn the_person_plans_to_slow_down_through_a_passage_and_walks_it() {
    // The straight path with a 0.8 m gap 10.0–10.2 m along it (the width square to the path,
    // as the world would measure it), walked at 0.7 m/s by a person who walks gaps under
    // 1.1 m at 0.3 m/s at most, behind a robot that could outrun them: the plan is 0.3 m/s
    // in the gap, no cap (1 m/s) from a metre either side, linear between; the robot, which
    // follows the person, goes through at about their slowed pace.
    let params = GuideParams {
        passage_width_m: 1.1,
        passage_speed_mps: 0.3,
        ..steady_walker()
    };
    let path = vec![Point2::new(0.0, 0.0), Point2::new(30.0, 0.0)];
    let width = |p: Point2<f64>, heading: f64| {
        assert!(heading.abs() < 1e-9, "square to the path: {heading}");
        if (9.99..=10.21).contains(&p.x) {
            0.8
        } else {
            2.0
        }
    };
    let guide = Guide::new(params, path.clone(), Hold::Both, 1)
        .unwrap()
        .slow_at_passages(width);
    for (s, want) in [
        (5.0, 1.0),
        (8.9, 1.0),
        (9.5, 0.65),
        (10.1, 0.3),
        (10.7, 0.65),
        (11.3, 1.0),
    ] {
        assert_abs_diff_eq!(guide.passage_speed_cap_mps(s), want, epsilon = 1e-9);
    }
    // Off (the default width 0), or a gap wider than the person's threshold: no plan.
    let off = Guide::new(steady_walker(), path.clone(), Hold::Both, 1)
        .unwrap()
        .slow_at_passages(width);
    let wide = Guide::new(
        GuideParams {
            passage_width_m: 0.7,
            ..params
        },
        path,
        Hold::Both,
        1,
    )
    .unwrap()
    .slow_at_passages(width);
    for s in [9.5, 10.1, 10.7] {
        assert_eq!(off.passage_speed_cap_mps(s), 1.0);
        assert_eq!(wide.passage_speed_cap_mps(s), 1.0);
    }
    // Walked: the robot's speed where it crosses the gap, against before and after.
    let run = follower_with(guide, 1.0, 25.0);
    let speed_near = |x0: f64, x1: f64| {
        let v: Vec<f64> = run
            .iter()
            .filter(|r| (x0..x1).contains(&r.1))
            .map(|r| r.2)
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    let (before, gap, after) = (
        speed_near(6.0, 8.0),
        speed_near(10.0, 10.2),
        speed_near(13.0, 15.0),
    );
    let pace = params.walking_speed_mps;
    assert!(
        (before - pace).abs() < 0.03 && (after - pace).abs() < 0.03,
        "{before} {after}"
    );
    assert!((0.25..0.45).contains(&gap), "{gap} m/s in the gap");
}

#[test]
fn a_robot_that_keeps_up_is_pulled_at_the_comfortable_pull() {
    // 10 N per gripper buys 0.8 m/s here: the robot could outrun the person, who sets the
    // pace at their walking speed with the comfortable pull.
    let params = steady_walker();
    let run = straight_follower(params, 1.0, 20.0);
    for &(t, pull, v) in run.iter().filter(|r| r.0 > 8.0) {
        assert!(pull <= params.comfortable_pull_n + 0.5, "{t} s: {pull} N");
        assert!(
            (v - params.walking_speed_mps).abs() < 0.02,
            "{t} s: {v} m/s"
        );
    }
}

#[test]
fn a_robot_slower_than_the_person_is_pulled_hard_then_comfortably_once_learnt() {
    // The robot tops out at 0.3 m/s, the person walks at 0.7: they pull harder, find it
    // buys nothing, and come back to the comfortable pull at the robot's pace.
    let params = steady_walker();
    let run = straight_follower(params, 0.3, 40.0);
    let peak = run.iter().map(|r| r.1).fold(0.0, f64::max);
    assert!(peak > 2.0 * params.comfortable_pull_n, "peak {peak} N");
    for &(t, pull, v) in run.iter().filter(|r| r.0 > 25.0) {
        assert!(pull <= params.comfortable_pull_n + 0.5, "{t} s: {pull} N");
        assert!((v - 0.3).abs() < 1e-9, "{t} s: {v} m/s");
    }
}

#[test]
fn the_pull_is_a_bounded_spring_damper() {
    let h = Vector3::new(1.0, 2.0, 0.9);
    let v = Vector3::new(0.3, -0.1, 0.0);
    assert_eq!(
        bounded_pull(h, v, h, v, 300.0, 30.0, 40.0),
        Vector3::zeros()
    );
    let f = bounded_pull(h, v, h - Vector3::new(0.01, 0.0, 0.0), v, 300.0, 30.0, 40.0);
    assert_abs_diff_eq!(f, Vector3::new(3.0, 0.0, 0.0), epsilon = 1e-12);
    let f = bounded_pull(h, v, h - Vector3::new(0.0, 1.0, 0.0), v, 300.0, 30.0, 40.0);
    assert_abs_diff_eq!(f, Vector3::new(0.0, 40.0, 0.0), epsilon = 1e-12);
}

#[test]
fn one_hand_holds_only_that_gripper_and_the_delay_is_honoured() {
    let params = GuideParams {
        reaction_delay_s: 0.3,
        ..GuideParams::default()
    };
    let mut guide = Guide::new(params, doorway_path(), Hold::Right, 0).expect("valid");
    let pose = start_pose();
    let dt = 0.01;
    let mut first_force_t = None;
    for k in 0..100 {
        let t = k as f64 * dt;
        let f = guide.step(t, dt, &pose, grippers_at(&pose), [Vector3::zeros(); 2]);
        assert!(f[0].is_none());
        let right = f[1].expect("right held");
        if first_force_t.is_none() && right.norm() > 1e-9 {
            first_force_t = Some(t);
        }
    }
    // The person starts walking at once; the hand acts on it 0.3 s later.
    let t = first_force_t.expect("pulls eventually");
    assert!((0.3 - 1e-9..0.32).contains(&t), "first force at {t} s");
}

/// A kinematic stand-in for the robot under guidance: arms of stiffness `k_A` in series with
/// the person (deflected by the last force), velocity `k_f F` and yaw rate `k_τ τ` within the
/// paper's limits.
/// Returns whether the guide finished, when, the largest distance of the robot's centre
/// from the path, and the furthest it got into the room (largest y).
fn follow_guide(guide: &mut Guide, seconds: f64) -> (bool, f64, f64, f64) {
    let (k_a, k_f, k_tau) = (150.0, 0.03, 0.08);
    let dt = 0.01;
    let mut pose = start_pose();
    let tau_arm = 0.1; // the arm's deflection settles to F / k_A with this time constant
    let mut deflection = [Vector3::zeros(); 2];
    let mut t = 0.0;
    let mut max_off_path: f64 = 0.0;
    let mut max_y: f64 = pose.y_m;
    let path = PathTrack::new(doorway_path()).expect("ok");
    while t < seconds && !guide.finished() {
        let grippers: [Vector3<f64>; 2] =
            std::array::from_fn(|i| world_point(&pose, HOME[i]) + deflection[i]);
        let f = guide.step(t, dt, &pose, grippers, [Vector3::zeros(); 2]);
        let forces = f.map(|f| f.unwrap_or_else(Vector3::zeros));
        for i in 0..2 {
            deflection[i] += (forces[i] / k_a - deflection[i]) * (dt / tau_arm);
        }
        let total: Vector3<f64> = forces.iter().sum();
        let torque: f64 = (0..2)
            .map(|i| {
                let r = grippers[i] - Vector3::new(pose.x_m, pose.y_m, 0.0);
                r.x * forces[i].y - r.y * forces[i].x
            })
            .sum();
        let (s, c) = pose.yaw_rad.sin_cos();
        let fb = Vector2::new(c * total.x + s * total.y, -s * total.x + c * total.y);
        let mut v = fb * k_f;
        if v.norm() > LIMITS.max_linear_mps {
            v *= LIMITS.max_linear_mps / v.norm();
        }
        let w = (k_tau * torque).clamp(-LIMITS.max_angular_radps, LIMITS.max_angular_radps);
        pose = pose.integrate(
            &Twist2 {
                x_mps: v.x,
                y_mps: v.y,
                yaw_radps: w,
            },
            dt,
        );
        max_off_path = max_off_path.max(path.project_within(pose.position(), 0.0, 1e9).1);
        max_y = max_y.max(pose.y_m);
        t += dt;
    }
    (guide.finished(), t, max_off_path, max_y)
}

#[test]
fn a_compliant_follower_is_led_along_the_doorway_path() {
    for seed in [0, 1, 5, 7, 11] {
        let mut guide =
            Guide::new(GuideParams::sample(seed), doorway_path(), Hold::Both, seed).expect("valid");
        let (finished, t, off, _) = follow_guide(&mut guide, 180.0);
        eprintln!(
            "guide seed {seed} both hands: finished {finished} in {t:.1} s, max {off:.3} m off \
             the path, peak force {:.1} N",
            guide.peak_force_n()
        );
        assert!(finished, "seed {seed}: not finished after {t} s");
        assert!(off < 0.5, "seed {seed}: {off} m off the path");
        assert!(guide.peak_force_n() <= guide.params().max_force_n + 1e-9);
    }
}

#[test]
fn a_one_handed_guide_pulls_the_follower_into_the_room() {
    // With one hand the person has no direct hold on the robot's yaw: this toy follower
    // gets into the room but is not brought round the loop reliably (see the report).
    for (seed, hold) in [(2, Hold::Left), (3, Hold::Right)] {
        let mut guide =
            Guide::new(GuideParams::sample(seed), doorway_path(), hold, seed).expect("valid");
        let (_, _, _, max_y) = follow_guide(&mut guide, 20.0);
        assert!(max_y > 3.3, "seed {seed} {hold:?}: only got to y = {max_y}");
        assert!(guide.peak_force_n() <= guide.params().max_force_n + 1e-9);
    }
}

proptest! {
    #[test]
    fn guide_force_is_bounded_and_finite(
        seed in 0u64..1000,
        moves in prop::collection::vec(
            (-0.5..0.5f64, -0.5..0.5f64, -1.0..1.0f64, -2.0..2.0f64, -2.0..2.0f64), 1..60),
        hold in prop_oneof![Just(Hold::Left), Just(Hold::Right), Just(Hold::Both)],
    ) {
        let params = GuideParams::sample(seed);
        let mut guide = Guide::new(params, doorway_path(), hold, seed).expect("valid");
        let mut pose = start_pose();
        let mut t = 0.0;
        for (dx, dy, dyaw, vx, vy) in moves {
            pose = Pose2::new(pose.x_m + dx * 0.1, pose.y_m + dy * 0.1, pose.yaw_rad + dyaw * 0.1);
            let g = grippers_at(&pose);
            let v = [Vector3::new(vx, vy, 0.1), Vector3::new(-vy, vx, 0.0)];
            let f = guide.step(t, 0.02, &pose, g, v);
            for (i, fi) in f.iter().enumerate() {
                prop_assert_eq!(fi.is_some(), hold.holds(i));
                if let Some(fi) = fi {
                    prop_assert!(fi.iter().all(|c| c.is_finite()));
                    prop_assert!(fi.norm() <= params.max_force_n * (1.0 + 1e-12));
                }
            }
            t += 0.02;
        }
        // Non-finite input: zero force, counted, state untouched.
        let before = guide.progress();
        let f = guide.step(t, 0.02, &Pose2::new(f64::NAN, 0.0, 0.0), grippers_at(&pose), [Vector3::zeros(); 2]);
        prop_assert!(f.iter().flatten().all(|f| *f == Vector3::zeros()));
        prop_assert_eq!(guide.rejected_inputs(), 1);
        prop_assert_eq!(guide.progress(), before);
    }
}

// ----- gamepad ---------------------------------------------------------------------------------

fn pad(lx: f64, rx: f64, ry: f64) -> GamepadState {
    let mut axes = [0.0; 4];
    axes[GamepadState::LEFT_X] = lx;
    axes[GamepadState::RIGHT_X] = rx;
    axes[GamepadState::RIGHT_Y] = ry;
    GamepadState { axes, enable: true }
}

#[test]
fn f710_mapping_signs_scale_and_dead_zone() {
    let t = f710_twist(&pad(0.0, 0.0, 1.0), &LIMITS);
    assert_eq!((t.x_mps, t.y_mps, t.yaw_radps), (0.45, 0.0, 0.0)); // right stick up: forward
    let t = f710_twist(&pad(0.0, 0.0, -1.0), &LIMITS);
    assert_eq!(t.x_mps, -0.45);
    let t = f710_twist(&pad(0.0, 1.0, 0.0), &LIMITS);
    assert_eq!((t.x_mps, t.y_mps), (0.0, -0.45)); // right stick right: move right
    let t = f710_twist(&pad(-1.0, 0.0, 0.0), &LIMITS);
    assert_eq!(t.yaw_radps, 0.5); // left stick left: turn left (counter-clockwise)
    let t = f710_twist(&pad(1.0, 0.0, 0.0), &LIMITS);
    assert_eq!(t.yaw_radps, -0.5);
    // Dead zone, then rescaled: half-way beyond the dead zone is half speed.
    let t = f710_twist(&pad(0.07, -0.08, 0.05), &LIMITS);
    assert_eq!(t, Twist2::ZERO);
    let half = F710_DEAD_ZONE + 0.5 * (1.0 - F710_DEAD_ZONE);
    assert_abs_diff_eq!(
        f710_twist(&pad(0.0, 0.0, half), &LIMITS).x_mps,
        0.225,
        epsilon = 1e-12
    );
    // Beyond ±1 is clamped; a diagonal is scaled to the speed limit.
    assert_eq!(f710_twist(&pad(0.0, 0.0, 3.0), &LIMITS).x_mps, 0.45);
    let t = f710_twist(&pad(0.0, 1.0, 1.0), &LIMITS);
    assert_abs_diff_eq!(t.x_mps.hypot(t.y_mps), 0.45, epsilon = 1e-12);
    assert_abs_diff_eq!(t.x_mps, -t.y_mps, epsilon = 1e-12);
    // Deadman released, or garbage: nothing.
    let mut released = pad(0.0, 0.0, 1.0);
    released.enable = false;
    assert_eq!(f710_twist(&released, &LIMITS), Twist2::ZERO);
    let t = f710_twist(&pad(f64::NAN, f64::INFINITY, 1.0), &LIMITS);
    assert_eq!((t.x_mps, t.y_mps, t.yaw_radps), (0.45, 0.0, 0.0));
}

/// Returns whether the operator finished, when, the operator, and the largest distance of
/// the robot's centre from the path anywhere and in the door.
fn drive_with_gamepad(seed: u64, params: GamepadParams) -> (bool, f64, GamepadOperator, f64, f64) {
    let path = doorway_path();
    let track = PathTrack::new(path.clone()).expect("ok");
    let mut op = GamepadOperator::new(params, path, seed).expect("valid");
    let mut pose = start_pose();
    let dt = 0.02;
    let mut t = 0.0;
    let mut max_off: f64 = 0.0;
    let mut max_off_door: f64 = 0.0;
    while t < 150.0 && !op.finished() {
        let state = op.step(t, dt, &pose);
        pose = pose.integrate(&f710_twist(&state, &LIMITS), dt);
        let off = track.project_within(pose.position(), 0.0, 1e9).1;
        max_off = max_off.max(off);
        // In the door: the footprint (0.31 m half-length) overlaps the door wall's depth.
        if (pose.y_m - 2.05).abs() < 0.36 {
            max_off_door = max_off_door.max(off);
        }
        t += dt;
    }
    (op.finished(), t, op, max_off, max_off_door)
}

#[test]
fn the_gamepad_operator_drives_an_ideal_robot_through_the_doorway_path() {
    for seed in 0..12 {
        let params = if seed == 0 {
            GamepadParams::default()
        } else {
            GamepadParams::sample(seed)
        };
        let (finished, t, op, off, off_door) = drive_with_gamepad(seed, params);
        eprintln!(
            "gamepad seed {seed}: finished {finished} in {t:.1} s, {} turns on the spot, max \
             {off:.3} m off the path ({off_door:.3} m in the door)",
            op.turns_on_spot()
        );
        assert!(
            off_door < 0.1, // 0.15 m of clearance on each side of the door when centred
            "seed {seed}: {off_door} m off the path in the door"
        );
        assert!(finished, "seed {seed}: not at the end after {t} s");
        assert!(op.turns_on_spot() >= 1, "the turn-around needs a stop");
        assert!(off < 0.3, "seed {seed}: {off} m off the path");
        assert_eq!(op.mode(), OperatorMode::Done);
    }
    // Deterministic.
    let (_, t1, _, _, _) = drive_with_gamepad(9, GamepadParams::sample(9));
    let (_, t2, _, _, _) = drive_with_gamepad(9, GamepadParams::sample(9));
    assert_eq!(t1, t2);
}

#[test]
fn the_operator_holds_the_deadman_until_done_and_stops_to_turn() {
    let mut op = GamepadOperator::new(GamepadParams::default(), doorway_path(), 4).expect("valid");
    // Robot facing away from the path: the operator turns on the spot, no forward stick.
    let pose = Pose2::new(0.0, 1.0, -FRAC_PI_2);
    let s = op.step(0.0, 0.02, &pose);
    assert!(s.enable);
    assert_eq!(op.mode(), OperatorMode::Turning);
    let t = f710_twist(&s, &LIMITS);
    assert_eq!((t.x_mps, t.y_mps), (0.0, 0.0)); // released sticks drift inside the dead zone
    assert!(t.yaw_radps.abs() > 0.2);
    assert_eq!(op.turns_on_spot(), 1);
    let s = op.step(0.02, 0.02, &Pose2::new(f64::NAN, 0.0, 0.0));
    assert_eq!(s, GamepadState::RELEASED);
    assert_eq!(op.rejected_inputs(), 1);
}

// ----- scripted --------------------------------------------------------------------------------

#[test]
fn scripted_segments_timing_frames_and_sums() {
    let forces = ScriptedForces::new(vec![
        ForceSegment {
            arm: ArmSide::Left,
            start_s: 1.0,
            end_s: 2.0,
            force_n: [10.0, 0.0, 0.0],
            frame: ForceFrame::Base,
        },
        ForceSegment {
            arm: ArmSide::Left,
            start_s: 1.5,
            end_s: 3.0,
            force_n: [0.0, 5.0, 0.0],
            frame: ForceFrame::World,
        },
        ForceSegment {
            arm: ArmSide::Right,
            start_s: 0.0,
            end_s: 0.5,
            force_n: [0.0, 0.0, -2.0],
            frame: ForceFrame::World,
        },
    ])
    .expect("valid");
    let pose = Pose2::new(3.0, 4.0, FRAC_PI_2); // facing world +y
    let at = |t: f64| forces.forces_at(t, &pose);
    assert_eq!(at(0.0)[0], None);
    assert_eq!(at(0.0)[1], Some(Vector3::new(0.0, 0.0, -2.0)));
    assert_eq!(at(0.5), [None, None]); // end is exclusive
    let f = at(1.0)[0].expect("active from start_s");
    assert_abs_diff_eq!(f, Vector3::new(0.0, 10.0, 0.0), epsilon = 1e-12); // base x → world y
    let f = at(1.7)[0].expect("both left segments");
    assert_abs_diff_eq!(f, Vector3::new(0.0, 15.0, 0.0), epsilon = 1e-12);
    assert_abs_diff_eq!(at(2.0)[0].expect("world one"), Vector3::new(0.0, 5.0, 0.0));
    assert_eq!(at(3.0), [None, None]);
    assert_eq!(forces.end_s(), 3.0);
}

#[test]
fn scripted_forces_deserialise_strictly_and_validate_naming_the_field() {
    #[derive(serde::Deserialize, Debug)]
    struct Scenario {
        forces: ScriptedForces,
    }
    let ok: Scenario = toml::from_str(
        r#"
        [[forces]]
        arm = "left"
        start_s = 1.0
        end_s = 3.0
        force_n = [20.0, 0.0, 0.0]

        [[forces]]
        arm = "right"
        start_s = 0.0
        end_s = 1.0
        force_n = [0.0, -5.0, 0.0]
        frame = "world"
        "#,
    )
    .expect("parses");
    assert_eq!(ok.forces.segments().len(), 2);
    assert_eq!(ok.forces.segments()[0].frame, ForceFrame::Base);
    assert_eq!(ok.forces.segments()[1].frame, ForceFrame::World);

    let unknown = toml::from_str::<Scenario>(
        r#"
        [[forces]]
        arm = "left"
        start_s = 1.0
        end_s = 3.0
        force_n = [20.0, 0.0, 0.0]
        duration_s = 2.0
        "#,
    )
    .expect_err("unknown field");
    assert!(unknown.to_string().contains("duration_s"), "{unknown}");

    let backwards = toml::from_str::<Scenario>(
        r#"
        [[forces]]
        arm = "left"
        start_s = 1.0
        end_s = 3.0
        force_n = [20.0, 0.0, 0.0]

        [[forces]]
        arm = "left"
        start_s = 2.0
        end_s = 1.0
        force_n = [20.0, 0.0, 0.0]
        "#,
    )
    .expect_err("end before start");
    assert!(backwards.to_string().contains("[1].end_s"), "{backwards}");

    match ScriptedForces::new(vec![ForceSegment {
        arm: ArmSide::Right,
        start_s: 0.0,
        end_s: 1.0,
        force_n: [0.0, f64::NAN, 0.0],
        frame: ForceFrame::Base,
    }]) {
        Err(PeopleError::Invalid { field, .. }) => assert_eq!(field, "[0].force_n[1]"),
        other => panic!("{other:?}"),
    }
}

/// A straight walk with a wall 5 cm beside the robot's left side (its nearest point at
/// `y = 0.30`, the wall at `y = 0.35`, told to the person every step): the person, whose
/// margin is 8 cm, moves both hands away from the wall by half the 3 cm shortfall, so each
/// gripper is pulled off the wall by about `k · 1.5 cm` (300 N/m: 4.5 N) once they react;
/// with the wall 20 cm away, beyond the margin, there is no sideways pull. With careful
/// pacing on (within 0.2 m, 0.6 of the pace at contact) they walk at
/// `0.6 + 0.4 · 0.05 / 0.2` = 0.7 of their pace.
#[test]
fn the_guide_pulls_the_robot_off_a_wall_inside_their_margin_and_may_walk_carefully() {
    let walk = |params: GuideParams, gap_m: f64| {
        let path = vec![Point2::new(0.0, 0.0), Point2::new(30.0, 0.0)];
        let mut guide = Guide::new(params, path, Hold::Both, 1).expect("valid");
        let (mut x, mut v, dt, mut t) = (0.0, 0.0, 0.01, 0.0);
        let (mut side_n, mut speed) = (Vec::new(), Vec::new());
        while t < 20.0 {
            let pose = Pose2::new(x, 0.0, 0.0);
            guide.see_wall(Point2::new(x, 0.30), Point2::new(x, 0.30 + gap_m), gap_m);
            let vel = Vector3::new(v, 0.0, 0.0);
            let f = guide.step(t, dt, &pose, grippers_at(&pose), [vel; 2]);
            let f = f.map(|f| f.expect("held"));
            v += ((0.04 * (f[0].x + f[1].x)).clamp(0.0, 1.0) - v) * (dt / 0.5);
            x += v * dt;
            if t > 10.0 {
                side_n.push([f[0].y, f[1].y]);
                speed.push(v);
            }
            t += dt;
        }
        (side_n, speed.iter().sum::<f64>() / speed.len() as f64)
    };
    let params = steady_walker();
    assert_eq!(params.wall_margin_m, 0.08);
    let (near, near_v) = walk(params, 0.05);
    for f in &near {
        for fy in f {
            assert!((fy + 300.0 * 0.5 * 0.03).abs() < 0.5, "{f:?}");
        }
    }
    let (far, far_v) = walk(params, 0.20);
    assert!(
        far.iter().flatten().all(|fy| fy.abs() < 1e-6),
        "{:?}",
        far[0]
    );
    // Careful pacing is off by default: the same pace near the wall as away from it.
    assert!((near_v - far_v).abs() < 0.01, "{near_v} {far_v}");
    assert!((far_v - params.walking_speed_mps).abs() < 0.02, "{far_v}");
    let careful = GuideParams {
        careful_clearance_m: 0.2,
        careful_speed_fraction: 0.6,
        ..params
    };
    let (_, careful_v) = walk(careful, 0.05);
    assert!(
        (careful_v - 0.7 * params.walking_speed_mps).abs() < 0.02,
        "{careful_v}"
    );
    // What the person cannot see, they ignore.
    let mut g = Guide::new(
        params,
        vec![Point2::new(0.0, 0.0), Point2::new(1.0, 0.0)],
        Hold::Both,
        1,
    )
    .expect("valid");
    g.see_wall(Point2::new(f64::NAN, 0.0), Point2::new(0.0, 0.0), 0.01);
    let pose = Pose2::new(0.0, 0.0, 0.0);
    let f = g.step(0.0, 0.01, &pose, grippers_at(&pose), [Vector3::zeros(); 2]);
    assert!(f.iter().flatten().all(|f| f.y.abs() < 1e-9), "{f:?}");
}

use std::f64::consts::{FRAC_PI_2, FRAC_PI_6, PI};

use approx::assert_abs_diff_eq;
use handguide_protocol::robot::{BaseDescription, RobotDescription};

use super::*;

fn irl1() -> BaseDescription {
    RobotDescription::irl1().base
}

/// Steer angle and drive speed that make wheel `w` agree with the rigid twist, computed here
/// from the geometry alone: heading along the steering-axis point's velocity (the branch
/// nearest 0), speed `v(r_c) · t`.
fn consistent_command(w: &handguide_protocol::robot::WheelDescription, t: &Twist2) -> WheelCommand {
    let [xs, ys] = w.steer_axis_xy_m;
    let vs = (t.x_mps - t.yaw_radps * ys, t.y_mps + t.yaw_radps * xs);
    let mut s = vs.1.atan2(vs.0);
    if s > FRAC_PI_2 {
        s -= PI;
    } else if s < -FRAC_PI_2 {
        s += PI;
    }
    let (sn, cs) = s.sin_cos();
    let (xc, yc) = (xs - w.contact_offset_m * sn, ys + w.contact_offset_m * cs);
    let vc = (t.x_mps - t.yaw_radps * yc, t.y_mps + t.yaw_radps * xc);
    // The contact velocity must be along t(s): check the test's own geometry.
    assert!((-sn * vc.0 + cs * vc.1).abs() < 1e-12);
    WheelCommand {
        steer_rad: s,
        drive_mps: cs * vc.0 + sn * vc.1,
    }
}

fn consistent_commands(desc: &BaseDescription, t: &Twist2) -> [WheelCommand; 4] {
    std::array::from_fn(|i| consistent_command(&desc.wheels[i], t))
}

fn run(plant: &mut BasePlant, cmds: &[WheelCommand; 4], seconds: f64, dt: f64) {
    let n = (seconds / dt).round() as usize;
    for _ in 0..n {
        plant.set_wheel_commands(cmds);
        plant.step(dt);
    }
}

#[test]
fn consistent_wheels_give_the_commanded_twist_and_the_closed_form_arc() {
    let desc = irl1();
    for twist in [
        Twist2 {
            x_mps: 0.3,
            y_mps: 0.1,
            yaw_radps: 0.4,
        },
        Twist2 {
            x_mps: -0.2,
            y_mps: 0.05,
            yaw_radps: -0.3,
        },
        Twist2 {
            x_mps: 0.0,
            y_mps: 0.3,
            yaw_radps: 0.0,
        },
    ] {
        let cmds = consistent_commands(&desc, &twist);
        let mut plant = BasePlant::new(&desc, Pose2::new(1.0, -2.0, 0.7)).expect("valid");
        run(&mut plant, &cmds, 3.0, 0.01); // converge: steer and drive reach their commands
        let b = plant.body_twist();
        assert_abs_diff_eq!(b.x_mps, twist.x_mps, epsilon = 1e-9);
        assert_abs_diff_eq!(b.y_mps, twist.y_mps, epsilon = 1e-9);
        assert_abs_diff_eq!(b.yaw_radps, twist.yaw_radps, epsilon = 1e-9);
        assert!(plant.slip_rms_mps() < 1e-9, "slip {}", plant.slip_rms_mps());

        let p0 = plant.pose();
        let len0 = plant.path_length_m();
        let duration = 4.0;
        run(&mut plant, &cmds, duration, 0.01);
        let p1 = plant.pose();
        let (vx, vy, w) = (twist.x_mps, twist.y_mps, twist.yaw_radps);
        let (x, y, yaw) = if w == 0.0 {
            let (s, c) = p0.yaw_rad.sin_cos();
            (
                p0.x_m + duration * (c * vx - s * vy),
                p0.y_m + duration * (s * vx + c * vy),
                p0.yaw_rad,
            )
        } else {
            let (t0, t1) = (p0.yaw_rad, p0.yaw_rad + w * duration);
            (
                p0.x_m + (vx * (t1.sin() - t0.sin()) + vy * (t1.cos() - t0.cos())) / w,
                p0.y_m + (vx * (t0.cos() - t1.cos()) + vy * (t1.sin() - t0.sin())) / w,
                t1,
            )
        };
        assert_abs_diff_eq!(p1.x_m, x, epsilon = 1e-8);
        assert_abs_diff_eq!(p1.y_m, y, epsilon = 1e-8);
        assert_abs_diff_eq!(wrap_angle(p1.yaw_rad - yaw), 0.0, epsilon = 1e-8);
        assert_abs_diff_eq!(
            plant.path_length_m() - len0,
            duration * vx.hypot(vy),
            epsilon = 1e-8
        );
    }
}

#[test]
fn the_result_does_not_depend_on_the_step_size() {
    let desc = irl1();
    let twist = Twist2 {
        x_mps: 0.3,
        y_mps: 0.0,
        yaw_radps: 0.5,
    };
    let cmds = consistent_commands(&desc, &twist);
    let mut coarse = BasePlant::new(&desc, Pose2::ORIGIN).expect("valid");
    let mut fine = coarse.clone();
    run(&mut coarse, &cmds, 2.0, 0.02);
    run(&mut fine, &cmds, 2.0, 0.001);
    // Same sub-steps (1 ms), same result.
    assert_abs_diff_eq!(coarse.pose().x_m, fine.pose().x_m, epsilon = 1e-9);
    assert_abs_diff_eq!(coarse.pose().yaw_rad, fine.pose().yaw_rad, epsilon = 1e-9);
}

#[test]
fn a_wheel_off_its_heading_scrubs() {
    let desc = irl1();
    let twist = Twist2 {
        x_mps: 0.3,
        y_mps: 0.0,
        yaw_radps: 0.2,
    };
    let mut cmds = consistent_commands(&desc, &twist);
    cmds[0].steer_rad += FRAC_PI_6; // front-left held 30° off
    let mut plant = BasePlant::new(&desc, Pose2::ORIGIN).expect("valid");
    run(&mut plant, &cmds, 3.0, 0.01);
    assert_abs_diff_eq!(
        plant.wheels()[0].steer_rad,
        cmds[0].steer_rad,
        epsilon = 1e-12
    );
    let b = plant.body_twist();
    let diff = (b.x_mps - twist.x_mps)
        .hypot(b.y_mps - twist.y_mps)
        .max((b.yaw_radps - twist.yaw_radps).abs());
    assert!(diff > 0.01, "twist {b:?} barely differs from {twist:?}");
    assert!(plant.slip_rms_mps() > 0.02, "slip {}", plant.slip_rms_mps());
}

#[test]
fn steering_in_place_with_compensated_drive_rolls_around_the_axis() {
    let desc = irl1();
    // All the same way: the left wheels (d > 0) would push forward, the right ones back.
    let target = [1.5; 4];
    let run_case = |compensate: bool| {
        let mut plant = BasePlant::new(&desc, Pose2::ORIGIN).expect("valid");
        let mut max_steady_twist: f64 = 0.0;
        for k in 0..200 {
            let wheels = plant.wheels();
            let cmds: [WheelCommand; 4] = std::array::from_fn(|i| WheelCommand {
                steer_rad: target[i],
                drive_mps: if compensate {
                    -desc.wheels[i].contact_offset_m * wheels[i].steer_rate_radps
                } else {
                    0.0
                },
            });
            plant.set_wheel_commands(&cmds);
            plant.step(0.005);
            // Steady phase: the steering is rate-limited at 1.5 rad/s and the drive has
            // caught up with −d ṡ (0.09 m/s at 0.8 m/s², 0.11 s).
            if (40..160).contains(&k) {
                let t = plant.body_twist();
                max_steady_twist = max_steady_twist
                    .max(t.x_mps.hypot(t.y_mps))
                    .max(t.yaw_radps.abs());
            }
        }
        let p = plant.pose();
        (p.x_m.hypot(p.y_m), p.yaw_rad.abs(), max_steady_twist)
    };
    let (moved, turned, steady) = run_case(true);
    assert!(steady < 1e-9, "steady twist {steady}");
    // Only the drive's acceleration ramp at the start and end leaves a trace.
    assert!(
        moved < 5e-3 && turned < 2e-2,
        "moved {moved} m, turned {turned} rad"
    );
    let (moved_u, turned_u, steady_u) = run_case(false);
    assert!(steady_u > 0.01, "uncompensated steering pushes the body");
    assert!(
        moved_u + 0.3 * turned_u > 10.0 * (moved + 0.3 * turned),
        "uncompensated {moved_u} m {turned_u} rad"
    );
}

#[test]
fn steer_rate_limit_is_respected() {
    let desc = irl1();
    let rate = desc.wheels[0].max_steer_rate_radps;
    let mut plant = BasePlant::new(&desc, Pose2::ORIGIN).expect("valid");
    let start = [WheelCommand {
        steer_rad: -FRAC_PI_2,
        drive_mps: 0.0,
    }; 4];
    run(&mut plant, &start, 3.0, 0.01);
    assert_abs_diff_eq!(plant.wheels()[0].steer_rad, -FRAC_PI_2, epsilon = 1e-9);
    let turn = [WheelCommand {
        steer_rad: FRAC_PI_2,
        drive_mps: 0.0,
    }; 4];
    let dt = 0.01;
    let mut t = 0.0;
    let mut reached = None;
    let mut prev = plant.wheels()[0].steer_rad;
    while t < 5.0 {
        plant.set_wheel_commands(&turn);
        plant.step(dt);
        t += dt;
        let s = plant.wheels()[0].steer_rad;
        assert!((s - prev).abs() <= rate * dt + 1e-12);
        assert!(plant.wheels()[0].steer_rate_radps.abs() <= rate + 1e-12);
        prev = s;
        if reached.is_none() && (s - FRAC_PI_2).abs() < 1e-3 {
            reached = Some(t);
        }
    }
    let reached = reached.expect("the steering gets there");
    assert!(reached >= PI / rate, "180° in {reached} s < π / {rate}");
    assert!(reached < PI / rate + 0.5, "180° in {reached} s");
}

#[test]
fn steer_commands_are_clamped_to_the_chassis_range() {
    let desc = irl1();
    let mut plant = BasePlant::new(&desc, Pose2::ORIGIN).expect("valid");
    let cmds = [WheelCommand {
        steer_rad: 3.0,
        drive_mps: 0.0,
    }; 4];
    run(&mut plant, &cmds, 4.0, 0.01);
    for (w, d) in plant.wheels().iter().zip(&desc.wheels) {
        assert!(w.steer_rad <= d.steer_max_rad + 1e-12);
        assert_abs_diff_eq!(w.steer_rad, d.steer_max_rad, epsilon = 1e-9);
    }
}

#[test]
fn drive_acceleration_and_speed_limits_are_respected() {
    let desc = irl1();
    let accel = desc.wheels[0].max_drive_accel_mps2;
    let vmax = desc.wheels[0].max_drive_speed_mps;
    let mut plant = BasePlant::new(&desc, Pose2::ORIGIN).expect("valid");
    let cmds = [WheelCommand {
        steer_rad: 0.0,
        drive_mps: 5.0,
    }; 4];
    let dt = 0.01;
    let mut prev = 0.0;
    let mut t = 0.0;
    let mut reached = None;
    for _ in 0..300 {
        plant.set_wheel_commands(&cmds);
        plant.step(dt);
        t += dt;
        let u = plant.wheels()[2].drive_mps;
        assert!(
            u - prev <= accel * dt + 1e-12,
            "accelerated {} in {dt} s",
            u - prev
        );
        assert!(u <= vmax + 1e-12);
        if reached.is_none() && u >= vmax - 1e-12 {
            reached = Some(t);
        }
        prev = u;
    }
    let reached = reached.expect("reaches the speed limit");
    assert!(reached >= vmax / accel - 1e-9, "{reached}");
    // Straight ahead with every wheel at steer 0: a pure translation at the speed limit.
    assert_abs_diff_eq!(plant.body_twist().x_mps, vmax, epsilon = 1e-12);
    assert_abs_diff_eq!(plant.body_twist().yaw_radps, 0.0, epsilon = 1e-12);
    assert!(plant.slip_rms_mps() < 1e-12);
}

#[test]
fn non_finite_commands_never_reach_the_state() {
    let desc = irl1();
    let mut plant = BasePlant::new(&desc, Pose2::ORIGIN).expect("valid");
    let good = [WheelCommand {
        steer_rad: 0.2,
        drive_mps: 0.3,
    }; 4];
    plant.set_wheel_commands(&good);
    let mut bad = good;
    bad[1].steer_rad = f64::NAN;
    bad[2].drive_mps = f64::INFINITY;
    bad[3] = WheelCommand {
        steer_rad: -0.1,
        drive_mps: 0.1,
    };
    for _ in 0..100 {
        plant.set_wheel_commands(&bad);
        plant.step(0.01);
        plant.step(f64::NAN); // ignored
        plant.step(-1.0); // ignored
    }
    assert_eq!(plant.rejected_commands(), 200);
    let held = plant.wheel_commands();
    assert_eq!(held[1], good[1]);
    assert_eq!(held[2], good[2]);
    assert_eq!(held[3], bad[3]);
    for w in plant.wheels() {
        assert!(
            w.steer_rad.is_finite() && w.drive_mps.is_finite() && w.steer_rate_radps.is_finite()
        );
    }
    let p = plant.pose();
    assert!(p.x_m.is_finite() && p.y_m.is_finite() && p.yaw_rad.is_finite());
    assert!(plant.body_twist().is_finite() && plant.slip_rms_mps().is_finite());
}

#[test]
fn frames_follow_the_pose() {
    let desc = irl1();
    let plant = BasePlant::new(&desc, Pose2::new(2.0, 1.0, FRAC_PI_2)).expect("valid");
    let p = plant.world_from_base_point(Vector3::new(0.5, 0.2, 1.1));
    assert_abs_diff_eq!(p, Vector3::new(1.8, 1.5, 1.1), epsilon = 1e-12);
    let f = Vector3::new(10.0, 0.0, -3.0); // world +x
    assert_abs_diff_eq!(
        plant.base_from_world_vector(f),
        Vector3::new(0.0, -10.0, -3.0),
        epsilon = 1e-12
    );
    assert_abs_diff_eq!(
        plant.world_from_base_vector(plant.base_from_world_vector(f)),
        f,
        epsilon = 1e-12
    );
    // Contact points: the front-left contact sits 6 cm outward (+y) at steer 0.
    let c = plant.wheels()[0].contact_in_base_m;
    assert_abs_diff_eq!(c, Vector2::new(0.21, 0.25), epsilon = 1e-12);
}

#[test]
fn point_velocity_includes_the_rotation() {
    let desc = irl1();
    let twist = Twist2 {
        x_mps: 0.0,
        y_mps: 0.0,
        yaw_radps: 0.5,
    };
    let cmds = consistent_commands(&desc, &twist);
    let mut plant = BasePlant::new(&desc, Pose2::ORIGIN).expect("valid");
    run(&mut plant, &cmds, 3.0, 0.01);
    let yaw = plant.pose().yaw_rad;
    // A point 1 m ahead moves at 0.5 m/s to the body's left.
    let v = plant.world_velocity_of_base_point(Vector3::new(1.0, 0.0, 1.0), Vector3::zeros());
    assert_abs_diff_eq!(
        v,
        Vector3::new(-0.5 * yaw.sin(), 0.5 * yaw.cos(), 0.0),
        epsilon = 1e-9
    );
}

#[test]
fn invalid_descriptions_are_refused_naming_the_field() {
    let mut desc = irl1();
    desc.wheels[2].max_steer_rate_radps = 0.0;
    match BasePlant::new(&desc, Pose2::ORIGIN) {
        Err(BasePlantError::Invalid { field, .. }) => {
            assert_eq!(field, "wheels[2].max_steer_rate_radps")
        }
        other => panic!("{other:?}"),
    }
    let mut desc = irl1();
    desc.wheels.pop();
    assert!(BasePlant::new(&desc, Pose2::ORIGIN).is_err());
    assert!(matches!(
        BasePlant::new(&irl1(), Pose2::new(f64::NAN, 0.0, 0.0)),
        Err(BasePlantError::Pose(_))
    ));
}

//! Per-step cost of guidance, steering and odometry (the control loop's base path).

use criterion::{Criterion, criterion_group, criterion_main};
use handguide_control::guidance::{ArmGuidanceInput, Guidance, PlanarWrench, Twist2};
use handguide_control::steering::{
    SteeringConfig, SteeringController, SteeringGeometry, WheelFeedback, twist_from_wheels,
    wheel_targets,
};
use handguide_protocol::robot::RobotDescription;
use std::hint::black_box;

fn benches(c: &mut Criterion) {
    let d = RobotDescription::irl1();
    let mut guidance = Guidance::from_description(&d.guidance, &d.limits).expect("irl1 guidance");
    let arms = [
        ArmGuidanceInput::new(PlanarWrench::new(6.0, 1.0, -1.5), 0.1, 0.0, 0.3),
        ArmGuidanceInput::new(PlanarWrench::new(5.0, 0.5, 1.2), 0.1, 0.0, 0.3),
    ];
    c.bench_function("guidance_step", |b| {
        b.iter(|| guidance.step(black_box(&arms), 0.01))
    });

    let geometry = SteeringGeometry::from_description(&d.base).expect("irl1 base");
    let cmd = Twist2::new(0.3, 0.05, 0.2);
    c.bench_function("wheel_targets", |b| {
        b.iter(|| {
            wheel_targets(
                &geometry,
                black_box(&cmd),
                &[0.0; 4],
                &[0.0; 4],
                SteeringConfig::default().branch_policy,
            )
        })
    });

    let mut ctl =
        SteeringController::new(geometry.clone(), SteeringConfig::default()).expect("config");
    let mut k = 0u64;
    c.bench_function("steering_step", |b| {
        b.iter(|| {
            k += 1;
            let w = 0.2 * ((k % 200) as f64 / 100.0 - 1.0);
            ctl.step(black_box(&Twist2::new(0.3, 0.05, w)), 0.01)
        })
    });

    let fb = wheel_targets(
        &geometry,
        &cmd,
        &[0.0; 4],
        &[0.0; 4],
        SteeringConfig::default().branch_policy,
    )
    .map(|t| WheelFeedback::new(t.steer_rad, t.drive_mps));
    c.bench_function("twist_from_wheels", |b| {
        b.iter(|| twist_from_wheels(&geometry, black_box(&fb)))
    });
}

criterion_group!(steering, benches);
criterion_main!(steering);

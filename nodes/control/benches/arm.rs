//! Per-cycle cost of the arm path: forward kinematics, Jacobian, gravity, impedance law and
//! force estimation in each mode, for one IRL-1 arm.

use criterion::{Criterion, criterion_group, criterion_main};
use handguide_control::dynamics::gravity_torques_into;
use handguide_control::estimator::{Estimator, EstimatorMode};
use handguide_control::impedance::ImpedanceController;
use handguide_control::kinematics::ArmModel;
use handguide_protocol::robot::RobotDescription;
use std::hint::black_box;

fn benches(c: &mut Criterion) {
    let d = RobotDescription::irl1();
    let model = ArmModel::new(&d.arms.left, d.gravity_mps2).expect("irl1 left arm");
    let q = [0.05, -0.4, 0.02, 0.85];
    let qd = [0.1, 0.0, 0.0, -0.1];

    c.bench_function("arm_forward", |b| b.iter(|| model.forward(black_box(&q))));

    let poses = model.forward(&q).expect("finite pose");
    c.bench_function("arm_hand_jacobian", |b| {
        b.iter(|| model.hand_jacobian(black_box(&poses)))
    });

    let mut tau = [0.0; 4];
    c.bench_function("arm_gravity_torques", |b| {
        b.iter(|| gravity_torques_into(&model, black_box(&poses), &mut tau))
    });

    let ctl = ImpedanceController::new(model.clone());
    c.bench_function("arm_impedance_cycle", |b| {
        b.iter(|| ctl.torques_into(black_box(&q), black_box(&qd), &mut tau))
    });

    let mut est = Estimator::new(&d.arms.left, d.gravity_mps2, &d.guidance).expect("estimator");
    for (name, mode) in [
        ("estimate_paper", EstimatorMode::Paper),
        ("estimate_exact_axial", EstimatorMode::ExactAxial),
        ("estimate_least_squares", EstimatorMode::ExactLeastSquares),
    ] {
        est.set_mode(mode);
        c.bench_function(name, |b| b.iter(|| est.estimate(black_box(&q))));
    }
}

criterion_group!(arm, benches);
criterion_main!(arm);

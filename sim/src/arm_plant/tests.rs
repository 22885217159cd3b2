use super::*;
use handguide_control::dynamics::{gravity_torques, link_com_m, potential_energy_j};
use handguide_control::impedance::ImpedanceController;
use handguide_protocol::robot::RobotDescription;
use nalgebra::{DMatrix, UnitQuaternion};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const HOME: [f64; 4] = [0.0, -0.45, 0.0, 0.9];
const DT: f64 = 0.001;

fn model() -> ArmModel {
    let robot = RobotDescription::irl1();
    ArmModel::new(&robot.arms.left, robot.gravity_mps2).unwrap()
}

fn plant(params: ArmPlantParams, q0: &[f64]) -> ArmPlant {
    ArmPlant::new(model(), params, q0).unwrap()
}

/// Random joint positions inside the limits, and velocities up to 2 rad/s.
fn random_states(n: usize) -> Vec<([f64; 4], [f64; 4])> {
    let m = model();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    (0..n)
        .map(|_| {
            let mut q = [0.0; 4];
            let mut qd = [0.0; 4];
            for i in 0..4 {
                let l = m.joints()[i].limits;
                q[i] = rng.random_range(l.min_rad..l.max_rad);
                qd[i] = rng.random_range(-2.0..2.0);
            }
            (q, qd)
        })
        .collect()
}

fn frames_at(q: &[f64; 4]) -> LinkFrames {
    let m = model();
    LinkFrames::new(&m, &m.forward(q).unwrap())
}

fn pad(v: &[f64; 4]) -> [f64; MAX_DOF] {
    let mut out = [0.0; MAX_DOF];
    out[..4].copy_from_slice(v);
    out
}

fn mass_dmatrix(q: &[f64; 4]) -> DMatrix<f64> {
    let m = frames_at(q).mass_matrix();
    DMatrix::from_fn(4, 4, |i, j| m[i][j])
}

// ---------------------------------------------------------------- rigid-body dynamics

#[test]
fn rnea_gravity_is_the_gradient_of_the_potential_energy() {
    let m = model();
    let g = m.gravity_mps2();
    let mut worst_fd: f64 = 0.0;
    let mut worst_ctl: f64 = 0.0;
    let mut states: Vec<[f64; 4]> = random_states(30).into_iter().map(|(q, _)| q).collect();
    states.push(HOME);
    states.push([0.0; 4]);
    for q in states {
        let tau = frames_at(&q).bias(&[0.0; MAX_DOF], g);
        let v = |q: &[f64; 4]| potential_energy_j(&m, &m.forward(q).unwrap());
        let h = 1e-6;
        for i in 0..4 {
            let (mut qp, mut qm) = (q, q);
            qp[i] += h;
            qm[i] -= h;
            let grad = (v(&qp) - v(&qm)) / (2.0 * h);
            worst_fd = worst_fd.max((tau[i] - grad).abs());
        }
        // And the control crate's Jacobian-transpose path agrees.
        let ctl = gravity_torques(&m, &q).unwrap();
        for i in 0..4 {
            worst_ctl = worst_ctl.max((tau[i] - ctl[i]).abs());
        }
        // The plant's own potential is the same function.
        let mut p = plant(ArmPlantParams::default(), &q);
        p.set_state(&q, &[0.0; 4]).unwrap();
        assert!((p.energy().potential_j - v(&q)).abs() < 1e-12);
    }
    eprintln!("gravity: |RNEA - dV/dq| <= {worst_fd:.2e} N·m, |RNEA - J^T mg| <= {worst_ctl:.2e}");
    assert!(worst_fd < 1e-7);
    assert!(worst_ctl < 1e-12);
}

#[test]
fn crba_mass_matrix_equals_rnea_columns() {
    let mut worst: f64 = 0.0;
    for (q, _) in random_states(30) {
        let frames = frames_at(&q);
        let crba = frames.mass_matrix();
        for j in 0..4 {
            let mut e = [0.0; MAX_DOF];
            e[j] = 1.0;
            let column = frames.inverse_dynamics(&[0.0; MAX_DOF], &e, 0.0);
            for i in 0..4 {
                worst = worst.max((crba[i][j] - column[i]).abs());
            }
        }
    }
    eprintln!("M(q): |CRBA - RNEA columns| <= {worst:.2e}");
    assert!(worst < 1e-14);
}

#[test]
fn mass_matrix_is_symmetric_positive_definite() {
    let mut worst_asym: f64 = 0.0;
    let mut smallest: f64 = f64::INFINITY;
    let mut states: Vec<[f64; 4]> = random_states(50).into_iter().map(|(q, _)| q).collect();
    // The straight arm: the roll joint's inertia is at its smallest.
    states.push([0.0; 4]);
    for q in states {
        let mm = mass_dmatrix(&q);
        worst_asym = worst_asym.max((&mm - mm.transpose()).amax());
        let eig = mm.clone().symmetric_eigen();
        smallest = smallest.min(eig.eigenvalues.min());
        assert!(mm.cholesky().is_some());
    }
    eprintln!("M(q): asymmetry <= {worst_asym:.2e}, smallest eigenvalue {smallest:.2e} kg·m²");
    assert!(worst_asym < 1e-14);
    assert!(smallest > 1e-4);
}

/// Ground truth: the kinetic energy of every body from its finite-differenced motion.
fn kinetic_energy_from_link_motion(q: &[f64; 4], qd: &[f64; 4]) -> f64 {
    let m = model();
    let h = 1e-6;
    let step = |s: f64| {
        let mut x = *q;
        for i in 0..4 {
            x[i] += s * qd[i];
        }
        m.forward(&x).unwrap()
    };
    let (plus, minus, now) = (step(h), step(-h), m.forward(q).unwrap());
    let mut t = 0.0;
    for i in 0..4 {
        let link = m.joints()[i].link;
        let v = (link_com_m(&m, &plus, i) - link_com_m(&m, &minus, i)) / (2.0 * h);
        let rp: UnitQuaternion<f64> = plus.base_from_joint()[i].rotation;
        let rm: UnitQuaternion<f64> = minus.base_from_joint()[i].rotation;
        let omega = (rp * rm.inverse()).scaled_axis() / (2.0 * h);
        let r = now.base_from_joint()[i].rotation.to_rotation_matrix();
        let [ixx, iyy, izz, ixy, ixz, iyz] = link.inertia_kgm2;
        let local = nalgebra::Matrix3::new(ixx, ixy, ixz, ixy, iyy, iyz, ixz, iyz, izz);
        let inertia = r.matrix() * local * r.matrix().transpose();
        t += 0.5 * link.mass_kg * v.norm_squared() + 0.5 * omega.dot(&(inertia * omega));
    }
    let vh = (plus.hand_position_m() - minus.hand_position_m()) / (2.0 * h);
    t + 0.5 * m.gripper_mass_kg() * vh.norm_squared()
}

#[test]
fn kinetic_energy_matches_finite_differenced_link_motion() {
    let mut worst: f64 = 0.0;
    for (q, qd) in random_states(30) {
        let mut p = plant(ArmPlantParams::default(), &q);
        p.set_state(&q, &qd).unwrap();
        let t_plant = p.energy().kinetic_j;
        let t_truth = kinetic_energy_from_link_motion(&q, &qd);
        assert!(t_truth > 0.0);
        worst = worst.max((t_plant - t_truth).abs() / t_truth);
    }
    eprintln!("kinetic energy: relative error <= {worst:.2e}");
    assert!(worst < 1e-7);
}

/// The velocity terms against Lagrange: `C q̇ = Ṁ q̇ − ∂(½ q̇ᵀ M q̇)/∂q`, both by finite
/// differences of the (separately validated) mass matrix.
#[test]
fn coriolis_terms_match_lagrange_equations() {
    let mut worst: f64 = 0.0;
    for (q, qd) in random_states(30) {
        let rnea = frames_at(&q).bias(&pad(&qd), 0.0);
        let h = 1e-6;
        let qdv = nalgebra::DVector::from_row_slice(&qd);
        let shifted = |s: f64, dir: &[f64; 4]| {
            let mut x = q;
            for i in 0..4 {
                x[i] += s * dir[i];
            }
            mass_dmatrix(&x)
        };
        let mdot = (shifted(h, &qd) - shifted(-h, &qd)) / (2.0 * h);
        let first = &mdot * &qdv;
        for i in 0..4 {
            let mut e = [0.0; 4];
            e[i] = 1.0;
            let dm = (shifted(h, &e) - shifted(-h, &e)) / (2.0 * h);
            let dt_dqi = 0.5 * qdv.dot(&(&dm * &qdv));
            worst = worst.max((rnea[i] - (first[i] - dt_dqi)).abs());
        }
    }
    eprintln!("Coriolis: |RNEA - Lagrange| <= {worst:.2e} N·m");
    assert!(worst < 1e-6);
}

#[test]
fn hand_velocity_is_the_derivative_of_the_hand_position() {
    let m = model();
    for (q, qd) in random_states(10) {
        let mut p = plant(ArmPlantParams::default(), &q);
        p.set_state(&q, &qd).unwrap();
        let h = 1e-6;
        let at = |s: f64| {
            let mut x = q;
            for i in 0..4 {
                x[i] += s * qd[i];
            }
            m.forward(&x).unwrap().hand_position_m()
        };
        let fd = (at(h) - at(-h)) / (2.0 * h);
        assert!((p.hand_velocity_base_mps() - fd).norm() < 1e-7);
        assert_eq!(p.hand_in_base_m(), m.forward(&q).unwrap().hand_position_m());
    }
}

// ---------------------------------------------------------------- closed loop with control

/// Runs the impedance controller around the plant at 1 kHz for `seconds`, calling
/// `each(plant)` after every step.
fn closed_loop(
    p: &mut ArmPlant,
    ctl: &ImpedanceController,
    seconds: f64,
    mut each: impl FnMut(&ArmPlant),
) {
    let mut tau = [0.0; 4];
    for _ in 0..(seconds / DT).round() as usize {
        ctl.torques_into(p.q_rad(), p.qd_radps(), &mut tau).unwrap();
        p.set_torque_command_nm(&tau).unwrap();
        p.step(DT);
        assert!(p.fault().is_none());
        each(p);
    }
}

fn controller() -> ImpedanceController {
    ImpedanceController::new(model())
}

/// Puts the arm at rest at `q` with the controller already holding it (its command
/// preloaded into the actuators, as on a robot whose loop was running).
fn put(p: &mut ArmPlant, ctl: &ImpedanceController, q: &[f64; 4]) {
    p.set_state(q, &[0.0; 4]).unwrap();
    let mut tau = [0.0; 4];
    ctl.torques_into(q, &[0.0; 4], &mut tau).unwrap();
    p.preload_torque_nm(&tau).unwrap();
}

#[test]
fn impedance_controlled_arm_holds_home_pose() {
    let ctl = controller();
    let mut p = plant(ArmPlantParams::default(), &HOME);
    put(&mut p, &ctl, &HOME);
    let mut drift: f64 = 0.0;
    closed_loop(&mut p, &ctl, 5.0, |p| {
        for i in 0..4 {
            drift = drift.max((p.q_rad()[i] - HOME[i]).abs());
        }
    });
    eprintln!("hold home: drift {drift:.2e} rad over 5 s");
    assert!(drift < 1e-3);
}

#[test]
fn free_tilt_joint_stays_where_it_is_put() {
    let ctl = controller();
    for tilt in [0.6, -0.9, 1.2] {
        let mut p = plant(ArmPlantParams::default(), &HOME);
        closed_loop(&mut p, &ctl, 0.5, |_| {});
        let mut q = HOME;
        q[1] = tilt;
        put(&mut p, &ctl, &q);
        let mut drift: f64 = 0.0;
        closed_loop(&mut p, &ctl, 5.0, |p| {
            drift = drift.max((p.q_rad()[1] - tilt).abs());
        });
        eprintln!("tilt put at {tilt}: drift {drift:.2e} rad over 5 s");
        assert!(drift < 1e-3);
    }
}

#[test]
fn free_tilt_joint_stays_where_a_person_lifts_it() {
    // A person lifts the hand with 2 N for 0.3 s, then lets go; once the arm has stopped
    // (friction and the 0.15 N·m·s/rad tilt damping), the tilt stays put.
    let ctl = controller();
    let mut p = plant(ArmPlantParams::default(), &HOME);
    put(&mut p, &ctl, &HOME);
    p.set_external_forces(&[ExternalForce::AtHand {
        force_base_n: Vector3::new(0.0, 0.0, 2.0),
    }]);
    closed_loop(&mut p, &ctl, 0.3, |_| {});
    p.set_external_forces(&[]);
    let mut settle_s = 0.0;
    closed_loop(&mut p, &ctl, 6.0, |p| {
        if p.qd_radps()[1].abs() > 1e-4 {
            settle_s += DT;
        }
    });
    let lifted = p.q_rad()[1];
    let mut drift: f64 = 0.0;
    closed_loop(&mut p, &ctl, 5.0, |p| {
        drift = drift.max((p.q_rad()[1] - lifted).abs());
    });
    eprintln!(
        "tilt lifted from {} to {lifted:.3} rad, moving for {settle_s:.2} s: drift {drift:.2e} rad over the next 5 s",
        HOME[1]
    );
    assert!(lifted > HOME[1] + 0.3);
    assert!(drift < 1e-3);
}

/// Settles the closed loop under constant `forces`, then checks the static balance the
/// stiffnesses predict: `k_i (q_ref,i − q_i) + (Jᵀ f)_i = 0` on every joint (k = 0 on the
/// free tilt, where it says the force has no moment about the tilt axis).
fn settled_balance_residual(forces: &[ExternalForce]) -> (f64, [f64; 4]) {
    let m = model();
    let ctl = controller();
    let mut p = plant(ArmPlantParams::default(), &HOME);
    p.set_external_forces(forces);
    closed_loop(&mut p, &ctl, 12.0, |_| {});
    let q: [f64; 4] = p.q_rad().try_into().unwrap();
    for (i, j) in m.joints().iter().enumerate() {
        assert!(
            q[i] > j.limits.min_rad && q[i] < j.limits.max_rad,
            "joint {i} at its limit"
        );
    }
    let poses = m.forward(&q).unwrap();
    let mut jtf = [0.0; 4];
    for f in forces {
        let (jac, force) = match f {
            ExternalForce::AtHand { force_base_n } => (m.hand_jacobian(&poses), force_base_n),
            ExternalForce::OnLink {
                link,
                point_in_link_m,
                force_base_n,
            } => (
                m.point_jacobian(
                    &poses,
                    *link,
                    &poses.point_in_base_m(*link, point_in_link_m),
                )
                .unwrap(),
                force_base_n,
            ),
        };
        let t = jac.linear.transpose() * force;
        for i in 0..4 {
            jtf[i] += t[i];
        }
    }
    let mut worst: f64 = 0.0;
    for i in 0..4 {
        let k = ctl.gains()[i].stiffness_nm_per_rad;
        let residual = k * (ctl.reference_rad()[i] - q[i]) + jtf[i];
        worst = worst.max(residual.abs());
    }
    assert!(p.qd_radps().iter().all(|v| v.abs() < 1e-3));
    (worst, q)
}

#[test]
fn constant_hand_force_settles_at_the_predicted_static_deflection() {
    let (residual, q) = settled_balance_residual(&[ExternalForce::AtHand {
        force_base_n: Vector3::new(10.0, 0.0, 0.0),
    }]);
    eprintln!("10 N forward: settled q = {q:.4?}, balance residual {residual:.2e} N·m");
    assert!(residual < 1e-3);
    // The pull straightens the elbow (forward force below... elbow below the line of pull).
    assert!(q[3] < HOME[3] - 0.05);
    // And the hand ends level with the tilt axis (no moment about it).
    let m = model();
    let poses = m.forward(&q).unwrap();
    assert!((poses.hand_position_m().z - poses.joint_origin_m(1).z).abs() < 1e-3);
}

#[test]
fn random_hand_and_link_forces_settle_at_their_static_balance() {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    let mut worst: f64 = 0.0;
    for case in 0..4 {
        // Pulls that keep the hand in front: a forward component, some sideways and vertical.
        let f = Vector3::new(
            rng.random_range(4.0..12.0),
            rng.random_range(-3.0..3.0),
            rng.random_range(-4.0..4.0),
        );
        let forces = if case == 3 {
            // A push on the forearm's middle (link 3, 12 cm along its x axis) plus the hand.
            vec![
                ExternalForce::AtHand { force_base_n: f },
                ExternalForce::OnLink {
                    link: 3,
                    point_in_link_m: Vector3::new(0.12, 0.0, 0.0),
                    force_base_n: Vector3::new(0.0, 0.0, -3.0),
                },
            ]
        } else {
            vec![ExternalForce::AtHand { force_base_n: f }]
        };
        let (residual, q) = settled_balance_residual(&forces);
        eprintln!("force {f:.2?} (case {case}): q = {q:.3?}, residual {residual:.2e} N·m");
        worst = worst.max(residual);
    }
    assert!(worst < 1e-3);
}

// ---------------------------------------------------------------- energy and passivity

/// Runs the plant with a zero torque command for `seconds` and returns the extremes of
/// `E(t) − E(0)` for `E` = kinetic + gravity + stop springs, and the potential-energy swing.
fn free_energy_excursion(p: &mut ArmPlant, seconds: f64) -> (f64, f64, f64) {
    let total = |p: &ArmPlant| p.energy().total_j() + p.limit_spring_energy_j();
    let e0 = total(p);
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    let (mut pe_lo, mut pe_hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for _ in 0..(seconds / DT).round() as usize {
        p.step(DT);
        let e = total(p) - e0;
        lo = lo.min(e);
        hi = hi.max(e);
        let pe = p.energy().potential_j;
        pe_lo = pe_lo.min(pe);
        pe_hi = pe_hi.max(pe);
    }
    assert!(p.fault().is_none());
    (lo, hi, pe_hi - pe_lo)
}

#[test]
fn lossless_free_arm_conserves_energy() {
    // Zero command from home: the arm falls, whips about (roll up to ~100 rad/s once the
    // elbow is straight) and bangs into the tilt, roll and elbow stops (conservative springs
    // here, no damping, no friction).
    let mut p = plant(ArmPlantParams::lossless(), &HOME);
    let (lo, hi, swing) = free_energy_excursion(&mut p, 5.0);
    eprintln!(
        "lossless with stops, 5 s: E - E0 in [{lo:+.2e}, {hi:+.2e}] J, potential swing {swing:.2} J"
    );
    assert!(swing > 3.0);
    assert!(hi < 1e-4 && lo > -1e-3);
}

#[test]
fn lossless_free_arm_without_stops_conserves_energy_tightly() {
    // The same 4-link pendulum with its stops removed: smooth dynamics, RK4 at its best.
    let robot = RobotDescription::irl1();
    let mut arm = robot.arms.left.clone();
    for j in &mut arm.joints {
        j.limits.min_rad = -1e6;
        j.limits.max_rad = 1e6;
    }
    let model = ArmModel::new(&arm, robot.gravity_mps2).unwrap();
    let mut p = ArmPlant::new(model, ArmPlantParams::lossless(), &HOME).unwrap();
    let (lo, hi, swing) = free_energy_excursion(&mut p, 5.0);
    eprintln!(
        "lossless without stops, 5 s: E - E0 in [{lo:+.2e}, {hi:+.2e}] J, potential swing {swing:.2} J"
    );
    assert!(swing > 3.0);
    assert!(hi.max(-lo) < 1e-4);
}

#[test]
fn friction_only_removes_energy() {
    let mut p = plant(ArmPlantParams::default(), &HOME);
    let total = |p: &ArmPlant| p.energy().total_j() + p.limit_spring_energy_j();
    let e0 = total(&p);
    let mut window_start = e0;
    let mut worst_rise: f64 = 0.0;
    for k in 1..=5000 {
        p.step(DT);
        if k % 50 == 0 {
            let e = total(&p);
            worst_rise = worst_rise.max(e - window_start);
            window_start = e;
        }
    }
    let e_end = total(&p);
    eprintln!(
        "with friction: lost {:.3} J over 5 s, worst 50 ms rise {worst_rise:.2e} J",
        e0 - e_end
    );
    assert!(e0 - e_end > 0.5);
    assert!(worst_rise < 1e-3);
}

/// Storage of the closed loop: kinetic + controller springs + stops, plus gravity potential
/// when the controller does not compensate it. (With compensation on, the controller supplies
/// exactly `dV/dt`, so the gravity potential cancels out of the balance.)
fn closed_loop_storage(p: &ArmPlant, ctl: &ImpedanceController) -> f64 {
    let e = p.energy();
    let springs: f64 = (0..4)
        .map(|i| {
            let k = ctl.gains()[i].stiffness_nm_per_rad;
            0.5 * k * (ctl.reference_rad()[i] - p.q_rad()[i]).powi(2)
        })
        .sum();
    let gravity = if ctl.gravity_compensation() {
        0.0
    } else {
        e.potential_j
    };
    e.kinetic_j + springs + gravity + p.limit_spring_energy_j()
}

#[test]
fn impedance_loop_never_gains_energy() {
    for compensate in [true, false] {
        let mut ctl = controller();
        ctl.set_gravity_compensation(compensate);
        let q0 = [0.5, 0.3, -0.4, 1.6];
        let mut p = plant(ArmPlantParams::lossless(), &q0);
        p.set_state(&q0, &[1.0, -1.0, 2.0, -2.0]).unwrap();
        let e0 = closed_loop_storage(&p, &ctl);
        let mut peak = e0;
        let mut window_start = e0;
        let mut worst_rise: f64 = 0.0;
        let mut k = 0;
        closed_loop(&mut p, &ctl, 5.0, |p| {
            let e = closed_loop_storage(p, &ctl);
            peak = peak.max(e);
            k += 1;
            if k % 20 == 0 {
                worst_rise = worst_rise.max(e - window_start);
                window_start = e;
            }
        });
        let e_end = closed_loop_storage(&p, &ctl);
        eprintln!(
            "impedance loop (gravity compensation {compensate}): storage {e0:.3} J -> {e_end:.3} J, peak above start {:.2e} J, worst 20 ms rise {worst_rise:.2e} J",
            peak - e0
        );
        assert!(peak - e0 < 1e-3);
        assert!(worst_rise < 1e-3);
        assert!(e_end < e0);
    }
}

// ---------------------------------------------------------------- actuators and inputs

#[test]
fn actuator_torque_is_a_first_order_lag_with_saturation() {
    let mut p = plant(ArmPlantParams::default(), &HOME);
    p.set_torque_command_nm(&[1.0, 0.0, 0.0, 50.0]).unwrap();
    assert_eq!(p.torque_command_nm(), &[1.0, 0.0, 0.0, 10.0]);
    for _ in 0..3 {
        p.step(DT);
    }
    // One time constant: 1 − e^{−1} of the step.
    let expected = 1.0 - (-1.0f64).exp();
    assert!((p.actuator_torque_nm()[0] - expected).abs() < 1e-12);
    assert!((p.actuator_torque_nm()[3] - 10.0 * expected).abs() < 1e-11);
    for _ in 0..100 {
        p.step(DT);
    }
    assert!(p.actuator_torque_nm()[3] <= 10.0);
    assert!((p.actuator_torque_nm()[3] - 10.0).abs() < 1e-12);
}

#[test]
fn bad_inputs_are_refused_and_the_previous_command_kept() {
    let mut p = plant(ArmPlantParams::default(), &HOME);
    p.set_torque_command_nm(&[0.5, 0.0, 0.0, 0.0]).unwrap();
    assert!(matches!(
        p.set_torque_command_nm(&[0.0; 3]),
        Err(ArmPlantError::WrongLength {
            expected: 4,
            got: 3,
            ..
        })
    ));
    assert!(matches!(
        p.set_torque_command_nm(&[0.0, f64::NAN, 0.0, 0.0]),
        Err(ArmPlantError::NonFinite { joint: 1, .. })
    ));
    assert_eq!(p.torque_command_nm(), &[0.5, 0.0, 0.0, 0.0]);

    let before = (p.q_rad().to_vec(), p.qd_radps().to_vec());
    p.step(f64::NAN);
    p.step(-0.001);
    p.step(f64::INFINITY);
    p.step(0.0);
    assert_eq!(p.rejected_steps(), 3);
    assert_eq!((p.q_rad().to_vec(), p.qd_radps().to_vec()), before);

    p.set_external_forces(&[
        ExternalForce::OnLink {
            link: 4,
            point_in_link_m: Vector3::zeros(),
            force_base_n: Vector3::x(),
        },
        ExternalForce::AtHand {
            force_base_n: Vector3::new(f64::NAN, 0.0, 0.0),
        },
        ExternalForce::AtHand {
            force_base_n: Vector3::x(),
        },
    ]);
    assert_eq!(p.rejected_external_forces(), 2);
    assert_eq!(p.external_forces().len(), 1);
    p.set_external_forces(&[]);
    assert!(p.external_forces().is_empty());

    assert!(ArmPlant::new(model(), ArmPlantParams::default(), &[0.0; 3]).is_err());
    assert!(
        ArmPlant::new(
            model(),
            ArmPlantParams::default(),
            &[0.0, f64::NAN, 0.0, 0.0]
        )
        .is_err()
    );
    let bad = ArmPlantParams {
        coulomb_friction_nm: -1.0,
        ..ArmPlantParams::default()
    };
    assert!(matches!(
        ArmPlant::new(model(), bad, &HOME),
        Err(ArmPlantError::InvalidParam {
            field: "coulomb_friction_nm",
            ..
        })
    ));
}

#[test]
fn a_diverging_simulation_stops_at_a_finite_state() {
    let mut p = plant(ArmPlantParams::default(), &HOME);
    p.set_external_forces(&[ExternalForce::AtHand {
        force_base_n: Vector3::new(1e300, 1e300, 1e300),
    }]);
    for _ in 0..10 {
        p.step(DT);
    }
    assert!(matches!(p.fault(), Some(ArmPlantError::Diverged { .. })));
    let all = p
        .q_rad()
        .iter()
        .chain(p.qd_radps())
        .chain(p.actuator_torque_nm());
    assert!(all.clone().all(|v| v.is_finite()));
    assert!(p.qd_radps().iter().all(|v| *v == 0.0));
    let frozen = p.q_rad().to_vec();
    p.step(DT);
    assert_eq!(p.q_rad(), &frozen[..]);
    // Putting the arm somewhere clears the fault.
    p.set_external_forces(&[]);
    p.set_state(&HOME, &[0.0; 4]).unwrap();
    assert!(p.fault().is_none());
    p.step(DT);
    assert!(p.q_rad().iter().all(|v| v.is_finite()));
}

#[test]
fn long_steps_are_split_and_the_plant_is_deterministic() {
    let mut a = plant(ArmPlantParams::default(), &HOME);
    let mut b = plant(ArmPlantParams::default(), &HOME);
    let cmd = [0.3, 2.0, -0.2, 1.0];
    a.set_torque_command_nm(&cmd).unwrap();
    b.set_torque_command_nm(&cmd).unwrap();
    a.step(0.004);
    for _ in 0..4 {
        b.step(0.001);
    }
    for (x, y) in a.q_rad().iter().zip(b.q_rad()) {
        assert!((x - y).abs() < 1e-12);
    }
    // A huge step stays stable (it is split into 1 ms substeps).
    a.step(0.5);
    assert!(a.fault().is_none());
}

#[test]
fn joint_stops_hold_the_arm() {
    // The tilt pushed down hard against its −1.4 rad stop: 5 N·m on a 300 N·m/rad spring.
    let mut p = plant(ArmPlantParams::default(), &[0.0, -1.3, 0.0, 0.9]);
    p.set_torque_command_nm(&[0.0, -5.0, 0.0, 0.0]).unwrap();
    for _ in 0..5000 {
        p.step(DT);
    }
    let tilt = p.q_rad()[1];
    assert!(tilt < -1.4 && tilt > -1.45, "tilt {tilt}");
    assert!(p.qd_radps().iter().all(|v| v.abs() < 1e-2));
}

//! Ground truth here never re-types the estimator's formulas: a known force `f` is applied
//! at the hand, the joint torques come from the Jacobian transpose `J_vᵀ f`
//! ([`ArmModel::hand_jacobian`], itself checked against finite differences of the forward
//! kinematics), and the arm is put in static equilibrium in one of two ways:
//!
//! - the spring references are set so that the arm balances `f` at a chosen pose,
//!   `q_ref = q − J_vᵀ f / k` on the stiff joints (random poses, the first tests);
//! - the references stay at the rest pose and the arm deflects under `f` until every spring
//!   balances its share at the deflected pose, or rests on a joint stop ([`TruthArm`],
//!   Newton's method with stops, along the loading path; the working-pose grid and the
//!   limit tests at the end). The free tilt is either held by the person (only the part of
//!   the pull with no moment about its axis loads the springs) or left free, turning until
//!   that moment vanishes or it lands on a stop.

use super::*;
use handguide_protocol::robot::{
    DhRow, JointDescription, JointImpedance, JointLimits, LinkInertial, Mount, RobotDescription,
    ToolDescription,
};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::FRAC_PI_2;

const HOME: [f64; 4] = [0.0, -0.45, 0.0, 0.9];

fn irl1(side_left: bool) -> Estimator {
    let robot = RobotDescription::irl1();
    let arm = if side_left {
        &robot.arms.left
    } else {
        &robot.arms.right
    };
    Estimator::new(arm, robot.gravity_mps2, &robot.guidance).unwrap()
}

fn joint(name: &str, role: JointRole, dh: DhRow, k: f64, neutral: f64) -> JointDescription {
    JointDescription {
        name: name.into(),
        role,
        dh,
        limits: JointLimits {
            min_rad: -3.0,
            max_rad: 3.0,
            max_velocity_radps: 3.0,
            max_torque_nm: 20.0,
        },
        link: LinkInertial {
            mass_kg: 0.5,
            com_m: [0.1, 0.0, 0.0],
            inertia_kgm2: [1e-3; 6],
        },
        impedance: JointImpedance {
            stiffness_nm_per_rad: k,
            damping_nms_per_rad: 0.1,
            neutral_rad: neutral,
        },
        can_node: 1,
    }
}

/// The paper's 3-DOF arm of Fig. 2 / Table I: L1 = 0.08 m, L2 = 0.30 m, L3 = 0.25 m,
/// k1 = 10, k3 = 5 (Table II), mounted 1 m up and 0.2 m to the left.
fn three_dof() -> Estimator {
    let row = |alpha_rad, a_m, d_m| DhRow {
        alpha_rad,
        a_m,
        d_m,
        theta_offset_rad: 0.0,
    };
    let arm = ArmDescription {
        base_from_arm0: Mount {
            xyz_m: [0.05, 0.2, 1.0],
            rpy_rad: [0.0, 0.0, 0.0],
        },
        joints: vec![
            joint("pan", JointRole::Pan, row(0.0, 0.0, 0.0), 10.0, 0.0),
            joint("tilt", JointRole::Tilt, row(FRAC_PI_2, 0.0, 0.08), 0.0, 0.0),
            joint("elbow", JointRole::Elbow, row(0.0, 0.30, 0.0), 5.0, 0.9),
        ],
        tool: ToolDescription {
            alpha_rad: 0.0,
            a_m: 0.25,
            d_m: 0.0,
            gripper_mass_kg: 0.3,
        },
    };
    Estimator::from_model(ArmModel::new(&arm, 9.81).unwrap(), 150.0).unwrap()
}

/// Joint torques of a hand force by the Jacobian transpose (the independent path).
fn joint_torques(est: &Estimator, q: &[f64], f: &Vector3<f64>) -> Vec<f64> {
    let poses = est.model().forward(q).unwrap();
    let jac = est.model().hand_jacobian(&poses);
    (jac.linear.transpose() * f).iter().copied().collect()
}

/// The references that put the arm in static equilibrium at `q` under `f`.
fn equilibrium_reference(est: &Estimator, q: &[f64], f: &Vector3<f64>) -> Vec<f64> {
    let tau = joint_torques(est, q, f);
    let tilt = est.model().joint_index(JointRole::Tilt).unwrap();
    assert!(
        tau[tilt].abs() < 1e-12,
        "test force is not admissible: {}",
        tau[tilt]
    );
    (0..q.len())
        .map(|i| {
            if i == tilt {
                q[i]
            } else {
                q[i] - tau[i] / est.stiffness_nm_per_rad()[i]
            }
        })
        .collect()
}

/// A force with no moment about the tilt axis: `v` minus its part along the tilt joint's
/// Jacobian column `Z2 × r_2H` (the zero-moment condition itself, not the estimator's basis).
fn admissible(est: &Estimator, q: &[f64], v: Vector3<f64>) -> Vector3<f64> {
    let poses = est.model().forward(q).unwrap();
    let tilt = est.model().joint_index(JointRole::Tilt).unwrap();
    let c = est
        .model()
        .hand_jacobian(&poses)
        .linear
        .column(tilt)
        .normalize();
    v - c * c.dot(&v)
}

fn relative_error(estimate: &Vector3<f64>, truth: &Vector3<f64>) -> f64 {
    (estimate - truth).norm() / truth.norm()
}

/// Runs `mode` at `n` random equilibria of `est` with poses from `pose`; returns the
/// worst relative error and how many samples were well conditioned.
fn random_equilibria(
    est: &mut Estimator,
    mode: EstimatorMode,
    seed: u64,
    n: usize,
    mut pose: impl FnMut(&mut ChaCha8Rng) -> Vec<f64>,
) -> (f64, usize) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    est.set_mode(mode);
    let mut worst: f64 = 0.0;
    let mut used = 0;
    for _ in 0..n {
        let q = pose(&mut rng);
        let v = Vector3::new(
            rng.random_range(-30.0..30.0),
            rng.random_range(-30.0..30.0),
            rng.random_range(-30.0..30.0),
        );
        let f = admissible(est, &q, v);
        if f.norm() < 1.0 {
            continue;
        }
        est.set_reference_rad(&equilibrium_reference(est, &q, &f))
            .unwrap();
        let e = est.estimate(&q).unwrap();
        let damped = e
            .conditioning
            .least_squares
            .is_some_and(|r| r.damping_m > 0.0);
        if !e.is_valid() || damped {
            continue;
        }
        used += 1;
        worst = worst.max(relative_error(&e.hand_force_n, &f));
        // The components add up and are orthogonal (f_A along r_2H, f_S across it).
        assert!((e.axial_force_n + e.side_force_n - e.hand_force_n).norm() < 1e-9);
        assert!(e.axial_force_n.dot(&e.side_force_n).abs() < 1e-6 * f.norm_squared());
    }
    (worst, used)
}

fn three_dof_pose(rng: &mut ChaCha8Rng) -> Vec<f64> {
    // Both elbow bend directions: the sign of the moment arm must be kept.
    let bend: f64 = rng.random_range(0.2..2.6);
    let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    vec![
        rng.random_range(-1.2..1.2),
        rng.random_range(-1.4..1.4),
        sign * bend,
    ]
}

fn irl1_pose(rng: &mut ChaCha8Rng) -> Vec<f64> {
    vec![
        rng.random_range(-1.2..1.2),
        rng.random_range(-1.4..1.4),
        rng.random_range(-0.8..0.8),
        rng.random_range(0.3..2.2),
    ]
}

#[test]
fn three_dof_exact_modes_recover_the_applied_force() {
    let mut est = three_dof();
    for mode in [EstimatorMode::ExactAxial, EstimatorMode::ExactLeastSquares] {
        let (worst, used) = random_equilibria(&mut est, mode, 11, 2000, three_dof_pose);
        eprintln!("3-DOF {mode:?}: worst relative error {worst:.2e} over {used} poses");
        assert!(used > 1800, "{used}");
        assert!(worst < 1e-6, "{mode:?}: {worst}");
    }
}

#[test]
fn irl1_least_squares_recovers_the_force_with_roll_deflected() {
    for left in [true, false] {
        let mut est = irl1(left);
        let (worst, used) = random_equilibria(
            &mut est,
            EstimatorMode::ExactLeastSquares,
            23,
            2000,
            irl1_pose,
        );
        eprintln!(
            "IRL-1 (left={left}) least squares: worst relative error {worst:.2e} over {used} poses"
        );
        assert!(used > 1800, "{used}");
        assert!(worst < 1e-6, "{worst}");
    }
}

#[test]
fn irl1_least_squares_deflects_roll_for_side_forces_and_stays_consistent() {
    // A side force twists the upper arm: the roll spring deflects, and the 3-row
    // least-squares system stays consistent (zero residual) at equilibrium.
    let mut est = irl1(true);
    est.set_mode(EstimatorMode::ExactLeastSquares);
    let f = admissible(&est, &HOME, Vector3::new(0.0, 10.0, 0.0));
    let reference = equilibrium_reference(&est, &HOME, &f);
    assert!(
        (reference[2] - HOME[2]).abs() > 0.1,
        "roll deflection {}",
        HOME[2] - reference[2]
    );
    est.set_reference_rad(&reference).unwrap();
    let e = est.estimate(&HOME).unwrap();
    let ls = e.conditioning.least_squares.unwrap();
    assert!(ls.residual_nm < 1e-12 && ls.damping_m == 0.0);
    assert!(ls.sigma_min_m > 0.05, "{ls:?}");
    assert!(relative_error(&e.hand_force_n, &f) < 1e-12);
}

#[test]
fn three_dof_closed_forms_equal_least_squares() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut est = three_dof();
    for _ in 0..200 {
        let q = three_dof_pose(&mut rng);
        let f = admissible(&est, &q, Vector3::new(3.0, -7.0, 2.0));
        est.set_reference_rad(&equilibrium_reference(&est, &q, &f))
            .unwrap();
        est.set_mode(EstimatorMode::ExactAxial);
        let a = est.estimate(&q).unwrap();
        est.set_mode(EstimatorMode::ExactLeastSquares);
        let b = est.estimate(&q).unwrap();
        if a.is_valid() && b.conditioning.least_squares.unwrap().damping_m == 0.0 {
            assert!((a.hand_force_n - b.hand_force_n).norm() < 1e-9);
            assert!((a.axial_force_n - b.axial_force_n).norm() < 1e-9);
        }
    }
}

#[test]
fn corrected_eq7_gives_the_exact_side_force_when_f_a_is_exact() {
    // Decompose a known force on the 3-DOF arm into its r̂_2H and Z3 parts (Z3 ∥ Z2 there),
    // feed the true f_A and the pan torque from Jᵀf to eq. 7: f_S comes out exact.
    let est = three_dof();
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let mut worst: f64 = 0.0;
    for _ in 0..1000 {
        let q = three_dof_pose(&mut rng);
        let poses = est.model().forward(&q).unwrap();
        let geometry = ArmGeometry::new(&poses, 0, 1, 2);
        let u = geometry.arm_direction().unwrap().into_inner();
        let (a, b) = (rng.random_range(-20.0..20.0), rng.random_range(-20.0..20.0));
        let f_a = u * a;
        let f_s = geometry.z3.into_inner() * b;
        let tau = joint_torques(&est, &q, &(f_a + f_s));
        if let Ok(estimate) = side_force_n(tau[0], &f_a, &geometry, 0.01) {
            worst = worst.max((estimate - f_s).norm() / (1.0 + b.abs()));
        }
    }
    eprintln!("eq. 7 corrected: worst error {worst:.2e} (relative to 1 N + |b|)");
    assert!(worst < 1e-9);
}

/// Static equilibrium under a force field `force(poses)` with the references fixed at
/// the rest pose and the tilt held at `tilt` (the person holds the arm at that height):
/// fixed-point iteration `q = q_ref + J(q)ᵀ f(q) / k` on the stiff joints.
fn settle(
    est: &Estimator,
    tilt: f64,
    force: impl Fn(&Estimator, &[f64]) -> Vector3<f64>,
) -> (Vec<f64>, Vector3<f64>) {
    let reference = est.reference_rad().to_vec();
    let mut q = reference.clone();
    q[1] = tilt;
    for _ in 0..500 {
        let f = force(est, &q);
        let tau = joint_torques(est, &q, &f);
        let next: Vec<f64> = (0..q.len())
            .map(|i| {
                if i == 1 {
                    tilt
                } else {
                    reference[i] + tau[i] / est.stiffness_nm_per_rad()[i]
                }
            })
            .collect();
        let step = next
            .iter()
            .zip(&q)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        q = next;
        if step < 1e-15 {
            break;
        }
    }
    let f = force(est, &q);
    let tau = joint_torques(est, &q, &f);
    for i in [0, 2, 3] {
        let spring = est.stiffness_nm_per_rad()[i] * (q[i] - reference[i]);
        assert!((spring - tau[i]).abs() < 1e-10, "not settled: joint {i}");
    }
    (q, f)
}

#[test]
fn paper_mode_scale_matches_the_documented_ratio() {
    // A small pull along the arm at IRL-1's home pose.
    let est = irl1(true);
    let axial = |est: &Estimator, q: &[f64]| {
        let poses = est.model().forward(q).unwrap();
        let r = poses.hand_position_m() - poses.joint_origin_m(1);
        r.normalize() * 0.1
    };
    let (q, f) = settle(&est, HOME[1], axial);
    let e = est.estimate(&q).unwrap();
    let ratio = e.axial_force_n.norm() / f.norm();
    // Prediction from the module docs: k_A (L2 L3 sin θ3 / l_A)² / k3.
    let (l2, l3, theta3) = (0.25_f64, 0.25_f64, 0.9_f64);
    let l_a = (l2 * l2 + l3 * l3 + 2.0 * l2 * l3 * theta3.cos()).sqrt();
    let predicted = 150.0 * (l2 * l3 * theta3.sin() / l_a).powi(2) / 5.0;
    eprintln!("paper-mode |f_A| ratio at home: measured {ratio:.4}, predicted {predicted:.4}");
    assert!(
        (ratio - predicted).abs() < 0.005 * predicted,
        "{ratio} vs {predicted}"
    );
    assert!((ratio - 0.355).abs() < 0.01);
    // Same direction as the pull.
    assert!(e.axial_force_n.dot(&f) > 0.0);
}

/// The pull a person's hand actually loads the arm with when they pull along `v`: the
/// part with a moment about the free tilt joint only swings the arm, so the springs see
/// the admissible projection.
fn pull(v: Vector3<f64>) -> impl Fn(&Estimator, &[f64]) -> Vector3<f64> {
    move |est, q| admissible(est, q, v)
}

const MODES: [EstimatorMode; 3] = [
    EstimatorMode::Paper,
    EstimatorMode::ExactAxial,
    EstimatorMode::ExactLeastSquares,
];

#[test]
fn pulling_one_gripper_forward_yaws_the_base_toward_that_side() {
    // docs/DESIGN.md §4.7: like a cart on castors; left hand pulled forward → forward and clockwise.
    for mode in MODES {
        let mut taus = [0.0; 2];
        for (k, left) in [true, false].into_iter().enumerate() {
            let mut est = irl1(left);
            est.set_mode(mode);
            let (q, _) = settle(&est, HOME[1], pull(Vector3::new(5.0, 0.0, 0.0)));
            let e = est.estimate(&q).unwrap();
            assert!(e.is_valid(), "{mode:?}");
            assert!(e.planar.fx_n > 0.5, "{mode:?}: fx {}", e.planar.fx_n);
            taus[k] = e.planar.tau_z_nm;
        }
        assert!(taus[0] < -0.1, "{mode:?}: left τz {}", taus[0]);
        assert!(taus[1] > 0.1, "{mode:?}: right τz {}", taus[1]);
        // Equal pulls on both arms go straight.
        assert!(
            (taus[0] + taus[1]).abs() < 1e-9 * taus[0].abs(),
            "{mode:?}: {taus:?}"
        );
    }
}

#[test]
fn exact_modes_report_the_true_forward_pull_at_home() {
    // The pull deflects the pan a little, which gives it a small side component that
    // twists the roll joint, which turns the elbow axis out of the tilt plane: both exact
    // modes account for it (the closed form used to ignore it and was off by 0.3 %).
    for (mode, tolerance) in [
        (EstimatorMode::ExactAxial, 1e-9),
        (EstimatorMode::ExactLeastSquares, 1e-9),
    ] {
        let mut est = irl1(true);
        est.set_mode(mode);
        let (q, f) = settle(&est, HOME[1], pull(Vector3::new(5.0, 0.0, 0.0)));
        let e = est.estimate(&q).unwrap();
        let error = relative_error(&e.hand_force_n, &f);
        eprintln!("{mode:?}: forward pull at home, relative error {error:.2e}");
        assert!(error < tolerance, "{mode:?}: {error}");
        let truth = BaseWrench::from_hand_force(&e.hand_position_m, &f).planar();
        assert!((e.planar.tau_z_nm - truth.tau_z_nm).abs() < tolerance * truth.tau_z_nm.abs());
    }
}

#[test]
fn tilting_the_arm_fades_the_planar_command() {
    // Section VI: the same horizontal pull, arm tilted up or down from level.
    let ups: Vec<f64> = (0..=10).map(|i| HOME[1] + 0.145 * f64::from(i)).collect();
    // Down to −1.35, just off the tilt's −1.4 stop (on the stop the estimate is invalid).
    let downs: Vec<f64> = (0..=10).map(|i| HOME[1] - 0.09 * f64::from(i)).collect();
    for mode in MODES {
        for sweep in [&ups, &downs] {
            let mut est = irl1(true);
            est.set_mode(mode);
            let mut previous = f64::INFINITY;
            let mut first = None;
            for &tilt in sweep {
                let (q, _) = settle(&est, tilt, pull(Vector3::new(5.0, 0.0, 0.0)));
                let e = est.estimate(&q).unwrap();
                let planar = e.planar.force_n();
                assert!(planar.is_finite());
                assert!(
                    planar <= previous + 1e-12,
                    "{mode:?} tilt {tilt}: {planar} > {previous}"
                );
                previous = planar;
                first.get_or_insert(planar);
            }
            let first = first.unwrap_or(0.0);
            let last_tilt = sweep[sweep.len() - 1];
            eprintln!(
                "{mode:?} tilt {last_tilt:+.2}: planar force {:.3} of level",
                previous / first
            );
            // Up to 1.0 rad (hand 1.45 rad up) it fades below 5 % (exact modes: cos² e,
            // 1.5 %; paper mode's f_S fades only as cos e); down to −1.35, next to the
            // tilt stop (hand 0.9 rad down), to about a third.
            let bound = if last_tilt > 0.0 { 0.05 } else { 0.40 };
            assert!(previous < bound * first, "{mode:?}: {previous} vs {first}");
        }
    }
}

#[test]
fn arm_tilted_to_plus_minus_1_2_rad_commands_less_than_level() {
    // q2 = +1.2 puts the hand slightly past vertical (1.65 rad up), q2 = −1.2 0.75 rad down.
    for mode in MODES {
        let mut est = irl1(true);
        est.set_mode(mode);
        let planar = |est: &Estimator, tilt| {
            let (q, _) = settle(est, tilt, pull(Vector3::new(5.0, 0.0, 0.0)));
            est.estimate(&q).unwrap().planar.force_n()
        };
        let level = planar(&est, HOME[1]);
        let up = planar(&est, 1.2);
        let down = planar(&est, -1.2);
        eprintln!(
            "{mode:?}: q2 = +1.2 → {:.3}, q2 = −1.2 → {:.3} of level",
            up / level,
            down / level
        );
        assert!(
            up < 0.05 * level && down < 0.75 * level,
            "{mode:?}: {up} {down} {level}"
        );
    }
}

#[test]
fn singular_poses_are_flagged_never_nan() {
    // Nearly straight elbow (0.02 rad, off its 0 rad stop): no axial sensitivity.
    let mut est = irl1(true);
    for mode in [EstimatorMode::ExactAxial, EstimatorMode::ExactLeastSquares] {
        est.set_mode(mode);
        let e = est.estimate(&[0.05, 0.0, 0.0, 0.02]).unwrap();
        assert!(!e.is_valid(), "{mode:?}");
        assert!(
            matches!(
                e.invalid_reason(),
                Some(
                    InvalidReason::ElbowMomentArmTooSmall { .. }
                        | InvalidReason::IllConditioned { .. }
                )
            ),
            "{mode:?}: {:?}",
            e.invalid_reason()
        );
        assert_eq!(e.hand_force_n, Vector3::zeros());
        assert_eq!(e.planar, PlanarWrench::ZERO);
        // Fully straight, the elbow rests on its stop: that reason comes first.
        let e = est.estimate(&[0.05, 0.0, 0.0, 0.0]).unwrap();
        assert!(matches!(
            e.invalid_reason(),
            Some(InvalidReason::JointAtLimit { joint: 3, role: JointRole::Elbow, limit_rad, .. })
                if limit_rad == 0.0
        ));
        assert_eq!(e.hand_force_n, Vector3::zeros());
    }
    // Hand straight above the tilt joint: the pan cannot tell a side force.
    est.set_mode(EstimatorMode::Paper);
    let up = FRAC_PI_2 - 0.45;
    let e = est.estimate(&[0.1, up, 0.0, 0.9]).unwrap();
    assert!(matches!(
        e.invalid_reason(),
        Some(InvalidReason::PanMomentArmTooSmall { moment_arm_m }) if moment_arm_m.abs() < 1e-9
    ));
    // ... but the pan torque and tilt still reach guidance (on-the-spot rotation).
    let input = e.guidance_input();
    assert!(input.valid && input.wrench == PlanarWrench::ZERO);
    assert!((input.pan_torque_nm - 1.0).abs() < 1e-12);
    assert_eq!(input.shoulder_tilt_rad, up);
}

#[test]
fn non_finite_or_missized_inputs_are_errors() {
    let est = irl1(false);
    let err = est.estimate(&[f64::NAN, 0.0, 0.0, 0.9]).unwrap_err();
    assert!(matches!(
        err,
        EstimatorError::Kinematics(KinematicsError::NonFinite { index: 0, .. })
    ));
    assert!(matches!(
        est.estimate(&[0.0; 3]),
        Err(EstimatorError::Kinematics(
            KinematicsError::WrongLength { .. }
        ))
    ));
    let mut est = est;
    assert!(est.set_k_a(-1.0).is_err());
    assert!(est.set_k_a(f64::INFINITY).is_err());
    assert!(est.set_stiffness(1, 5.0).is_err(), "tilt stays free");
    assert!(est.set_stiffness(0, 0.0).is_err());
    assert!(est.set_reference_rad(&[0.0, 0.0, f64::NAN, 0.9]).is_err());
    assert!(
        est.set_thresholds(EstimatorThresholds {
            min_moment_arm_m: 0.05,
            damping_onset_m: 0.01,
            ..EstimatorThresholds::default()
        })
        .is_err()
    );
    for margin in [-0.01, f64::NAN] {
        let t = EstimatorThresholds::default();
        let bad_tilt = EstimatorThresholds {
            tilt_limit_margin_rad: margin,
            ..t
        };
        let bad_joint = EstimatorThresholds {
            joint_limit_margin_rad: margin,
            ..t
        };
        assert!(est.set_thresholds(bad_tilt).is_err());
        assert!(est.set_thresholds(bad_joint).is_err());
    }
    assert_eq!(est.thresholds(), EstimatorThresholds::default());
    assert_eq!(est.k_a(), 150.0);
}

#[test]
fn reference_arm_length_is_the_published_045_m() {
    let est = irl1(true);
    assert!((est.reference_arm_length_m() - 0.450).abs() < 1e-3);
}

#[test]
fn mode_switch_takes_effect_at_run_time() {
    let mut est = irl1(true);
    let q = [0.0, -0.45, 0.0, 0.88];
    let paper = est.estimate(&q).unwrap();
    est.set_mode(EstimatorMode::ExactAxial);
    let exact = est.estimate(&q).unwrap();
    assert_eq!(exact.mode, EstimatorMode::ExactAxial);
    // Elbow extended by 0.02 rad: a pull; paper mode reads about a third of it.
    assert!(paper.axial_force_n.x > 0.0 && exact.axial_force_n.x > 0.0);
    let ratio = paper.axial_force_n.norm() / exact.axial_force_n.norm();
    assert!((0.3..0.4).contains(&ratio), "{ratio}");
}

proptest! {
    #[test]
    fn any_finite_pose_gives_finite_outputs(
        q in prop::array::uniform4(-4.0f64..4.0),
        mode in prop::sample::select(MODES.to_vec()),
        left in any::<bool>(),
    ) {
        let mut est = irl1(left);
        est.set_mode(mode);
        let e = est.estimate(&q).unwrap();
        let scalars = [e.arm_length_m, e.hand_elevation_rad, e.pan_torque_nm,
            e.conditioning.pan_moment_arm_m, e.conditioning.elbow_moment_arm_m];
        let all = e.hand_force_n.iter()
            .chain(e.axial_force_n.iter())
            .chain(e.side_force_n.iter())
            .chain(e.base_wrench.torque_nm.iter())
            .chain(scalars.iter());
        for v in all {
            prop_assert!(v.is_finite());
        }
        prop_assert!(e.planar.is_finite());
        if !e.is_valid() {
            prop_assert_eq!(e.hand_force_n, Vector3::zeros());
        }
    }

    #[test]
    fn three_dof_recovers_random_forces(
        q in (-1.2f64..1.2, -1.4f64..1.4, 0.3f64..2.5),
        ab in (-40.0f64..40.0, -40.0f64..40.0),
    ) {
        // f = a r̂_2H + b Z3 exactly as the brief's admissible set.
        let mut est = three_dof();
        est.set_mode(EstimatorMode::ExactAxial);
        let q = [q.0, q.1, q.2];
        let poses = est.model().forward(&q).unwrap();
        let r = poses.hand_position_m() - poses.joint_origin_m(1);
        let f = r.normalize() * ab.0 + poses.joint_axis(2).into_inner() * ab.1;
        prop_assume!(f.norm() > 1.0);
        est.set_reference_rad(&equilibrium_reference(&est, &q, &f)).unwrap();
        let e = est.estimate(&q).unwrap();
        prop_assume!(e.is_valid());
        prop_assert!(relative_error(&e.hand_force_n, &f) < 1e-6);
    }
}

// ----------------------------------------------------------------------------------------
// Ground truth with fixed spring references: the arm as the robot has it. The springs keep
// their rest angles, a known force loads the hand, and the joints move until every spring
// balances its share `J_v(q)ᵀ f` at the deflected pose (or rests on a stop). Nothing here uses
// the estimator's formulas: only the forward kinematics and its Jacobian (checked against
// finite differences in `kinematics`), the zero-moment condition of the free tilt joint
// (the tilt column of `J_v`) and Newton's method.

/// How the free tilt joint is kept in a ground-truth equilibrium.
#[derive(Debug, Clone, Copy)]
enum TiltHold {
    /// The person holds the arm at this tilt while pulling along `v`: the force the hand
    /// takes is the part of `v` with no moment about the tilt axis (the rest would only
    /// swing the arm).
    Held(f64),
    /// The tilt is fixed at this angle (resting on a stop) and the full pull `v` is applied;
    /// the stop takes the moment about the tilt axis.
    Fixed(f64),
}

/// The arm as the ground truth sees it: kinematics, real stiffnesses, rest angles and stops,
/// read from the robot description (never from the estimator).
struct TruthArm {
    model: ArmModel,
    k: Vec<f64>,
    q_ref: Vec<f64>,
    min: Vec<f64>,
    max: Vec<f64>,
    tilt: usize,
}

/// A static equilibrium: joint angles, the force at the hand, which joints rest on a stop,
/// and the external moment about the tilt axis (0 when held; the stop's load when fixed).
#[derive(Debug, Clone)]
struct Truth {
    q: Vec<f64>,
    f: Vector3<f64>,
    on_stop: Vec<bool>,
    tilt_moment_nm: f64,
}

impl Truth {
    fn any_on_stop(&self) -> bool {
        self.on_stop.iter().any(|&s| s)
    }
}

impl TruthArm {
    fn new(arm: &ArmDescription) -> Self {
        let model = ArmModel::new(arm, 9.81).unwrap();
        let tilt = model.joint_index(JointRole::Tilt).unwrap();
        Self {
            k: arm
                .joints
                .iter()
                .map(|j| j.impedance.stiffness_nm_per_rad)
                .collect(),
            q_ref: arm.joints.iter().map(|j| j.impedance.neutral_rad).collect(),
            min: arm.joints.iter().map(|j| j.limits.min_rad).collect(),
            max: arm.joints.iter().map(|j| j.limits.max_rad).collect(),
            model,
            tilt,
        }
    }

    fn irl1(left: bool) -> Self {
        let robot = RobotDescription::irl1();
        Self::new(if left {
            &robot.arms.left
        } else {
            &robot.arms.right
        })
    }

    /// The springs' rest angles (the impedance controller's references).
    fn with_reference(mut self, q_ref: &[f64]) -> Self {
        self.q_ref = q_ref.to_vec();
        self
    }

    /// With the roll spring this stiff (the paper's intent: "high stiffness").
    fn with_roll_stiffness(mut self, k: f64) -> Self {
        let roll = self.model.joint_index(JointRole::Roll).unwrap();
        self.k[roll] = k;
        self
    }

    /// `J_vᵀ f`: the external torque of a hand force on every joint (virtual work).
    fn torques(&self, q: &[f64], f: &Vector3<f64>) -> Vec<f64> {
        let poses = self.model.forward(q).unwrap();
        (self.model.hand_jacobian(&poses).linear.transpose() * f)
            .iter()
            .copied()
            .collect()
    }

    /// The fraction of a pull along `v` that is admissible at `q` (1 = no tilt moment).
    fn admissible_fraction(&self, q: &[f64], v: &Vector3<f64>) -> f64 {
        let poses = self.model.forward(q).unwrap();
        let c = self
            .model
            .hand_jacobian(&poses)
            .linear
            .column(self.tilt)
            .normalize();
        (v - c * c.dot(v)).norm() / v.norm()
    }

    /// The force the hand applies at pose `q` for a pull `v`.
    fn force(&self, q: &[f64], hold: TiltHold, v: &Vector3<f64>) -> Vector3<f64> {
        match hold {
            TiltHold::Fixed(_) => *v,
            TiltHold::Held(_) => {
                // Remove the part along the tilt joint's Jacobian column Z2 × r_2H: the
                // zero-moment condition itself, not the estimator's basis.
                let poses = self.model.forward(q).unwrap();
                let c = self
                    .model
                    .hand_jacobian(&poses)
                    .linear
                    .column(self.tilt)
                    .normalize();
                v - c * c.dot(v)
            }
        }
    }

    /// Spring torque minus external torque on the unknown joints.
    fn residual(&self, q: &[f64], hold: TiltHold, v: &Vector3<f64>, unknown: &[usize]) -> Vec<f64> {
        let f = self.force(q, hold, v);
        let tau = self.torques(q, &f);
        unknown
            .iter()
            .map(|&i| self.k[i] * (q[i] - self.q_ref[i]) - tau[i])
            .collect()
    }

    /// Newton's method on the unknown joints (finite-difference Jacobian, backtracking).
    fn newton(&self, q: &mut [f64], hold: TiltHold, v: &Vector3<f64>, unknown: &[usize]) -> bool {
        let n = unknown.len();
        let norm = |r: &[f64]| r.iter().fold(0.0_f64, |m, x| m.max(x.abs()));
        let mut r = self.residual(q, hold, v, unknown);
        for _ in 0..100 {
            if norm(&r) < TRUTH_TOLERANCE_NM {
                return true;
            }
            let mut jac = nalgebra::DMatrix::zeros(n, n);
            let h = 1e-6;
            for (col, &j) in unknown.iter().enumerate() {
                let mut qp = q.to_vec();
                let mut qm = q.to_vec();
                qp[j] += h;
                qm[j] -= h;
                let rp = self.residual(&qp, hold, v, unknown);
                let rm = self.residual(&qm, hold, v, unknown);
                for row in 0..n {
                    jac[(row, col)] = (rp[row] - rm[row]) / (2.0 * h);
                }
            }
            let Some(step) = jac.lu().solve(&nalgebra::DVector::from_column_slice(&r)) else {
                return false;
            };
            let mut alpha = 1.0;
            loop {
                let mut trial = q.to_vec();
                for (k, &j) in unknown.iter().enumerate() {
                    trial[j] -= alpha * step[k];
                }
                let rt = self.residual(&trial, hold, v, unknown);
                if norm(&rt) < norm(&r) || alpha < 1e-6 {
                    q.copy_from_slice(&trial);
                    r = rt;
                    break;
                }
                alpha *= 0.5;
            }
        }
        norm(&r) < TRUTH_TOLERANCE_NM
    }

    /// Settles the stiff joints at pull `v` from the pose `q` (updated in place): Newton's
    /// method on the joints off their stops; a joint past a stop is put on it, and a joint on
    /// a stop leaves it when the pull no longer presses it there. `false` if that does not
    /// settle: a held pull is not conservative (its direction follows the pose), and past a
    /// few stops it can have no static equilibrium at all (the person would have to change
    /// it), seen as a joint that is pushed past its stop when free and pulled off it when on.
    #[must_use]
    fn settle_stiff(
        &self,
        q: &mut [f64],
        on_stop: &mut [bool],
        hold: TiltHold,
        v: &Vector3<f64>,
    ) -> bool {
        let dof = self.model.dof();
        for _ in 0..20 {
            let unknown: Vec<usize> = (0..dof)
                .filter(|&i| i != self.tilt && !on_stop[i])
                .collect();
            if !self.newton(q, hold, v, &unknown) {
                // No equilibrium near the last one: the arm snaps through (a pushed arm
                // swings out sideways once the push beats the pan spring, like a strut
                // buckling). Follow it the way it moves, then let Newton finish.
                self.relax(q, on_stop, hold, v);
                continue;
            }
            let over = unknown
                .iter()
                .map(|&i| (i, (q[i] - self.max[i]).max(self.min[i] - q[i])))
                .filter(|&(_, d)| d > 0.0)
                .max_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((i, _)) = over {
                q[i] = q[i].clamp(self.min[i], self.max[i]);
                on_stop[i] = true;
                continue;
            }
            let f = self.force(q, hold, v);
            let tau = self.torques(q, &f);
            let release = (0..dof).find(|&i| {
                on_stop[i] && i != self.tilt && {
                    // The stop's share of the load: it can only push back into the range.
                    let stop = tau[i] - self.k[i] * (q[i] - self.q_ref[i]);
                    if q[i] >= self.max[i] {
                        stop < 0.0
                    } else {
                        stop > 0.0
                    }
                }
            });
            match release {
                Some(i) => on_stop[i] = false,
                None => return true,
            }
        }
        false
    }

    /// Overdamped quasi-static motion: every stiff joint moves against its unbalanced torque
    /// (a fifth of the spring's step per iteration), and stops clamp it. Ends near a stable
    /// equilibrium, with the joints it pressed onto a stop marked.
    fn relax(&self, q: &mut [f64], on_stop: &mut [bool], hold: TiltHold, v: &Vector3<f64>) {
        let dof = self.model.dof();
        for _ in 0..200_000 {
            let f = self.force(q, hold, v);
            let tau = self.torques(q, &f);
            let mut worst: f64 = 0.0;
            for i in (0..dof).filter(|&i| i != self.tilt) {
                let r = self.k[i] * (q[i] - self.q_ref[i]) - tau[i];
                let next = (q[i] - 0.2 * r / self.k[i]).clamp(self.min[i], self.max[i]);
                on_stop[i] = next == self.min[i] || next == self.max[i];
                if !on_stop[i] {
                    worst = worst.max(r.abs());
                }
                q[i] = next;
            }
            if worst < 1e-6 {
                return;
            }
        }
        panic!("no equilibrium for {v:?} at {hold:?}: relaxation does not settle");
    }

    /// The equilibria along a loading path: the pull `direction` (unit) grows from 0 through
    /// each of `magnitudes_n` (ascending) in steps of at most 2 N, so the arm follows the
    /// physical path (and picks the branch a person would get). One [`Truth`] per magnitude,
    /// up to the first that has no equilibrium.
    fn loading_path(
        &self,
        hold: TiltHold,
        direction: &Vector3<f64>,
        magnitudes_n: &[f64],
    ) -> Vec<Truth> {
        let dof = self.model.dof();
        let (TiltHold::Held(t) | TiltHold::Fixed(t)) = hold;
        let mut q = self.q_ref.clone();
        q[self.tilt] = t;
        let mut on_stop = vec![false; dof];
        let mut done = 0.0;
        let mut out = Vec::with_capacity(magnitudes_n.len());
        for &target in magnitudes_n {
            let steps = ((target - done) / 2.0).ceil().max(1.0) as usize;
            for k in 1..=steps {
                let magnitude = done + (target - done) * k as f64 / steps as f64;
                if !self.settle_stiff(&mut q, &mut on_stop, hold, &(direction * magnitude)) {
                    return out;
                }
            }
            done = target;
            out.push(self.check(&q, &on_stop, hold, &(direction * target)));
        }
        out
    }

    /// The equilibrium under pull `v` (see [`TruthArm::loading_path`]).
    fn equilibrium(&self, hold: TiltHold, v: Vector3<f64>) -> Truth {
        let direction = v.normalize();
        self.loading_path(hold, &direction, &[v.norm()])
            .pop()
            .expect("no static equilibrium")
    }

    /// Asserts that `q` is an equilibrium and packs it.
    fn check(&self, q: &[f64], on_stop: &[bool], hold: TiltHold, v: &Vector3<f64>) -> Truth {
        let f = self.force(q, hold, v);
        let tau = self.torques(q, &f);
        for i in 0..q.len() {
            if i == self.tilt {
                continue;
            }
            let spring = self.k[i] * (q[i] - self.q_ref[i]);
            if on_stop[i] {
                assert!(q[i] == self.min[i] || q[i] == self.max[i]);
            } else {
                assert!(
                    (spring - tau[i]).abs() <= TRUTH_TOLERANCE_NM,
                    "joint {i} not balanced"
                );
                assert!((self.min[i]..=self.max[i]).contains(&q[i]));
            }
        }
        let mut on_stop = on_stop.to_vec();
        match hold {
            TiltHold::Held(_) => assert!(tau[self.tilt].abs() < 1e-9, "pull not admissible"),
            TiltHold::Fixed(t) => {
                on_stop[self.tilt] = t <= self.min[self.tilt] || t >= self.max[self.tilt];
            }
        }
        Truth {
            q: q.to_vec(),
            f,
            on_stop,
            tilt_moment_nm: tau[self.tilt],
        }
    }

    /// Where the free tilt comes to rest under the full pull `v`, starting at `tilt`: it
    /// turns the way the pull's moment drives it until that moment vanishes (a stable rest,
    /// found by bisection) or it reaches a stop (which then takes the moment).
    fn settle_free_tilt(&self, tilt: f64, v: Vector3<f64>) -> Truth {
        let (lo, hi) = (self.min[self.tilt], self.max[self.tilt]);
        let at = |t: f64| self.equilibrium(TiltHold::Fixed(t), v);
        let mut t = tilt;
        let direction = at(t).tilt_moment_nm.signum();
        loop {
            let next = (t + 0.02 * direction).clamp(lo, hi);
            let trial = at(next);
            if trial.tilt_moment_nm.signum() != direction {
                let (mut a, mut b) = (t, next);
                for _ in 0..60 {
                    let m = 0.5 * (a + b);
                    if at(m).tilt_moment_nm.signum() == direction {
                        a = m;
                    } else {
                        b = m;
                    }
                }
                return at(0.5 * (a + b));
            }
            if next <= lo || next >= hi {
                return trial;
            }
            t = next;
        }
    }
}

/// The ground truth's equilibria balance every spring to this torque (N·m): a few hundred
/// ulps of the largest torques involved (≈ 30 N·m).
const TRUTH_TOLERANCE_NM: f64 = 1e-12;

/// Bound on the exact modes' relative error `|f̂ − f| / |f|` against the ground truth, where
/// valid and undamped. Its budget: the truth's torque tolerance (1e-12 N·m) divided by the
/// smallest singular value allowed before damping (0.02 m) is 5e-11 N, 2.5e-11 of the
/// smallest force of the grid (2 N); 1e-9 leaves room for the rounding of the solves.
const EXACT_RELATIVE_BOUND: f64 = 1e-9;

/// Pull directions in `{B}` (x forward, y left, z up): the six axes, the twelve edge
/// diagonals and the eight corner diagonals.
const DIRECTIONS: [(&str, [f64; 3]); 26] = [
    ("forward", [1.0, 0.0, 0.0]),
    ("backward", [-1.0, 0.0, 0.0]),
    ("left", [0.0, 1.0, 0.0]),
    ("right", [0.0, -1.0, 0.0]),
    ("up", [0.0, 0.0, 1.0]),
    ("down", [0.0, 0.0, -1.0]),
    ("fwd-left", [1.0, 1.0, 0.0]),
    ("fwd-right", [1.0, -1.0, 0.0]),
    ("back-left", [-1.0, 1.0, 0.0]),
    ("back-right", [-1.0, -1.0, 0.0]),
    ("fwd-up", [1.0, 0.0, 1.0]),
    ("fwd-down", [1.0, 0.0, -1.0]),
    ("back-up", [-1.0, 0.0, 1.0]),
    ("back-down", [-1.0, 0.0, -1.0]),
    ("left-up", [0.0, 1.0, 1.0]),
    ("left-down", [0.0, 1.0, -1.0]),
    ("right-up", [0.0, -1.0, 1.0]),
    ("right-down", [0.0, -1.0, -1.0]),
    ("fwd-left-up", [1.0, 1.0, 1.0]),
    ("fwd-left-down", [1.0, 1.0, -1.0]),
    ("fwd-right-up", [1.0, -1.0, 1.0]),
    ("fwd-right-down", [1.0, -1.0, -1.0]),
    ("back-left-up", [-1.0, 1.0, 1.0]),
    ("back-left-down", [-1.0, 1.0, -1.0]),
    ("back-right-up", [-1.0, -1.0, 1.0]),
    ("back-right-down", [-1.0, -1.0, -1.0]),
];

/// Pull magnitudes of the grid (N).
const MAGNITUDES_N: [f64; 6] = [2.0, 5.0, 10.0, 20.0, 40.0, 60.0];

/// A pull the person's held arm takes mostly as a swing about the tilt (less than this
/// fraction admissible, at the start or at the end of the loading) is left out: its
/// admissible remainder has little to do with the direction's name.
const MIN_ADMISSIBLE_FRACTION: f64 = 0.3;

/// The working poses: spring references (pan, roll at rest, elbow) and the held tilt, home
/// first.
fn working_poses() -> Vec<[f64; 4]> {
    let mut poses = vec![HOME];
    for tilt in [-1.2, -0.95, -0.7, -0.45, -0.2, 0.05, 0.3] {
        for elbow in [0.4, 0.65, 0.9, 1.15, 1.4] {
            for pan in [-0.5, -0.25, 0.0, 0.25, 0.5] {
                let pose = [pan, tilt, 0.0, elbow];
                if pose != HOME {
                    poses.push(pose);
                }
            }
        }
    }
    poses
}

/// One ground-truth equilibrium of the grid.
#[derive(Debug, Clone)]
struct Case {
    left: bool,
    pose: [f64; 4],
    direction: usize,
    magnitude_n: f64,
    truth: Truth,
}

/// The grid's equilibria, and how many loadings had none.
struct Grid {
    cases: Vec<Case>,
    /// Loadings (pose, direction, magnitude) with enough admissible force.
    attempted: usize,
    /// Of those, the ones without a static equilibrium (see [`TruthArm::settle_stiff`]).
    unsettled: usize,
}

/// Every grid equilibrium: the left arm at every working pose, the right arm at home and at
/// two other poses, for every direction and magnitude. Computed once for all tests.
fn grid() -> &'static Grid {
    static GRID: std::sync::OnceLock<Grid> = std::sync::OnceLock::new();
    GRID.get_or_init(|| {
        let mut cases = Vec::new();
        let (mut attempted, mut unsettled) = (0, 0);
        let poses = working_poses();
        let right: Vec<[f64; 4]> = vec![HOME, [0.5, -0.45, 0.0, 0.9], [-0.5, 0.0, 0.0, 1.4]];
        for (left, poses) in [(true, &poses), (false, &right)] {
            for pose in poses {
                let arm = TruthArm::irl1(left).with_reference(pose);
                for (d, (_, v)) in DIRECTIONS.iter().enumerate() {
                    let v = Vector3::from(*v).normalize();
                    if arm.admissible_fraction(pose, &v) < MIN_ADMISSIBLE_FRACTION {
                        continue;
                    }
                    let path = arm.loading_path(TiltHold::Held(pose[1]), &v, &MAGNITUDES_N);
                    attempted += MAGNITUDES_N.len();
                    unsettled += MAGNITUDES_N.len() - path.len();
                    for (truth, &magnitude_n) in path.into_iter().zip(&MAGNITUDES_N) {
                        if truth.f.norm() < MIN_ADMISSIBLE_FRACTION * magnitude_n {
                            attempted -= 1;
                            continue;
                        }
                        cases.push(Case {
                            left,
                            pose: *pose,
                            direction: d,
                            magnitude_n,
                            truth,
                        });
                    }
                }
            }
        }
        Grid {
            cases,
            attempted,
            unsettled,
        }
    })
}

/// The estimator of a grid case: the arm's springs referenced at the case's pose.
fn estimator_for(left: bool, pose: &[f64; 4], mode: EstimatorMode) -> Estimator {
    static ARMS: std::sync::OnceLock<[Estimator; 2]> = std::sync::OnceLock::new();
    let arms = ARMS.get_or_init(|| [irl1(true), irl1(false)]);
    let mut est = arms[usize::from(!left)].clone();
    est.set_reference_rad(pose).unwrap();
    est.set_mode(mode);
    est
}

/// What one mode made of one grid case.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Outcome {
    /// Valid, undamped: the relative error `|f̂ − f| / |f|`.
    Read(f64),
    /// Valid but damped (least squares near a singularity): the relative error.
    Damped(f64),
    /// Valid as the springs' saturated reading (least squares with too many stiff joints on
    /// their stops to read past): the relative error.
    Saturated(f64),
    /// Invalid because a joint is at (or within its margin of) a limit.
    AtLimit,
    /// Invalid for a singular pose.
    Singular(InvalidReason),
}

fn outcome(case: &Case, mode: EstimatorMode) -> (Outcome, ForceEstimate) {
    let est = estimator_for(case.left, &case.pose, mode);
    let e = est.estimate(&case.truth.q).unwrap();
    let error = relative_error(&e.hand_force_n, &case.truth.f);
    let damped = e
        .conditioning
        .least_squares
        .is_some_and(|r| r.damping_m > 0.0);
    let o = match e.invalid_reason() {
        None if !e.conditioning.saturated_stops.is_empty() => Outcome::Saturated(error),
        None if damped => Outcome::Damped(error),
        None => Outcome::Read(error),
        Some(InvalidReason::JointAtLimit { .. }) => Outcome::AtLimit,
        Some(r) => Outcome::Singular(r),
    };
    (o, e)
}

/// A joint of the truth pose lies within the estimator's default margin of one of the
/// description's limits (tilt and stiff joints have their own margins).
fn within_limit_margin(left: bool, q: &[f64]) -> bool {
    (0..q.len()).any(|j| joint_within_limit_margin(left, q, j))
}

/// Joint `j` of the truth pose lies within the estimator's default margin of a limit.
fn joint_within_limit_margin(left: bool, q: &[f64], joint: usize) -> bool {
    static ROBOT: std::sync::OnceLock<RobotDescription> = std::sync::OnceLock::new();
    let robot = ROBOT.get_or_init(RobotDescription::irl1);
    let arm = if left {
        &robot.arms.left
    } else {
        &robot.arms.right
    };
    let t = EstimatorThresholds::default();
    let (j, q) = (&arm.joints[joint], q[joint]);
    let margin = if j.role == JointRole::Tilt {
        t.tilt_limit_margin_rad
    } else {
        t.joint_limit_margin_rad
    };
    q <= j.limits.min_rad + margin || q >= j.limits.max_rad - margin
}

/// One mode over the whole grid.
#[derive(Debug, Clone, Default)]
struct ModeStats {
    /// Per direction: cases read (valid), flagged at a limit, worst relative error (undamped)
    /// at up to 10 N and at any magnitude.
    read: [usize; 26],
    at_limit: [usize; 26],
    worst_small: [f64; 26],
    worst: [f64; 26],
    /// Per direction and magnitude, at the left arm's home pose: the relative error, `NaN`
    /// when flagged at a limit, `None` when the pull is not admissible there.
    home: [[Option<f64>; 6]; 26],
    /// Same place: the angle (degrees) between the estimated and the true planar force
    /// `(f_Bx, f_By)`, the part guidance turns into a velocity.
    home_planar_angle_deg: [[Option<f64>; 6]; 26],
    /// Same place: `|f̂| / |f|`.
    home_ratio: [[Option<f64>; 6]; 26],
    /// Largest axial pull read with the roll at rest (within 0.02 rad), as a fraction of what
    /// the arm's full stretch gives the virtual spring, `k_A (L2 + L3 − l_A,ref)` (the reach
    /// `L2 + L3` is 0.5 m on IRL-1).
    largest_axial_of_saturation: f64,
    /// Largest `|f̂| / |f|`.
    largest_ratio: f64,
    /// Per magnitude, worst relative error (undamped) anywhere.
    worst_by_magnitude: [f64; 6],
    /// Read cases per magnitude, and all cases per magnitude.
    read_by_magnitude: [usize; 6],
    cases_by_magnitude: [usize; 6],
    /// Worst relative error of the undamped estimates.
    worst_undamped: f64,
    /// Least-squares estimates that were damped (relative errors).
    damped: Vec<f64>,
    /// Largest spring deflections among the cases read: pan, roll, elbow.
    largest_deflection_rad: [f64; 3],
    /// Cases whose truth has a stiff joint on a stop (the tilt is held): all of them, and
    /// those read past the stop, per number of stiff joints on stops (index 1 and 2).
    stop_cases: [usize; 3],
    read_past_stops: [usize; 3],
    /// Same split: those given as a saturated reading.
    saturated: [usize; 3],
    /// Over the saturated readings: the largest angle (degrees) between the estimated and
    /// the true planar force, and the range of `|f̂_xy| / |f_xy|`.
    saturated_worst_planar_angle_deg: f64,
    saturated_planar_ratio: (f64, f64),
}

/// Runs `mode` over the grid, asserting what holds in every mode: a truth with a joint on a
/// stop is flagged [`InvalidReason::JointAtLimit`] in paper mode, and in the exact modes
/// either flagged or read past the stop (then exactly, by the bounds of the callers, and
/// naming every joint the truth has on a stop) or, least squares with too few springs off
/// their stops, given as the springs' saturated reading (naming only joints the truth has
/// on a stop, never more than the true planar force and within 90° of it); that flag is
/// raised only when a joint is within its margin of a limit; no grid pose is singular;
/// damped estimates never overstate the force and point its way.
fn mode_stats(mode: EstimatorMode) -> ModeStats {
    let g = grid();
    // The grid is representative: hardly any loading without an equilibrium.
    assert!(
        g.unsettled * 1000 < g.attempted,
        "{} of {} loadings unsettled",
        g.unsettled,
        g.attempted
    );
    let mut s = ModeStats::default();
    for c in &g.cases {
        let (o, e) = outcome(c, mode);
        let m = MAGNITUDES_N
            .iter()
            .position(|&m| m == c.magnitude_n)
            .unwrap();
        let d = c.direction;
        s.cases_by_magnitude[m] += 1;
        if c.truth.any_on_stop() {
            let stiff_on_stops = (0..4).filter(|&j| j != 1 && c.truth.on_stop[j]).count();
            let read = matches!(o, Outcome::Read(_) | Outcome::Damped(_));
            if let Outcome::Saturated(_) = o {
                assert!(
                    mode == EstimatorMode::ExactLeastSquares && !c.truth.on_stop[1],
                    "{mode:?}: a saturated reading of {c:?}"
                );
                for j in e.conditioning.saturated_stops.iter() {
                    assert!(
                        joint_within_limit_margin(c.left, &c.truth.q, j),
                        "{mode:?}: joint {j} is off its stop: {c:?}"
                    );
                }
                s.saturated[stiff_on_stops.min(2)] += 1;
            } else if mode == EstimatorMode::Paper || c.truth.on_stop[1] || !read {
                assert_eq!(
                    o,
                    Outcome::AtLimit,
                    "{mode:?}: a stop read as a spring: {c:?}"
                );
            } else {
                for j in (0..4).filter(|&j| c.truth.on_stop[j]) {
                    assert!(
                        e.conditioning.read_past_stops.contains(j),
                        "{mode:?}: joint {j} on its stop read as a spring: {c:?} {e:?}"
                    );
                }
                s.read_past_stops[stiff_on_stops.min(2)] += 1;
            }
            s.stop_cases[stiff_on_stops.min(2)] += 1;
        }
        match o {
            Outcome::Saturated(_) => {
                assert!(
                    within_limit_margin(c.left, &c.truth.q),
                    "{mode:?}: saturated off the stops: {c:?}"
                );
                let (estimate, truth) = (e.hand_force_n.xy(), c.truth.f.xy());
                let ratio = estimate.norm() / truth.norm();
                let cos = estimate.dot(&truth) / (estimate.norm() * truth.norm());
                let angle = cos.clamp(-1.0, 1.0).acos().to_degrees();
                assert!(
                    ratio <= 1.0 + 1e-9 && angle < 90.0,
                    "{mode:?}: saturated reading {:?} for {:?}",
                    e.hand_force_n,
                    c.truth.f
                );
                s.saturated_worst_planar_angle_deg = s.saturated_worst_planar_angle_deg.max(angle);
                let (lo, hi) = s.saturated_planar_ratio;
                s.saturated_planar_ratio = if lo == 0.0 && hi == 0.0 {
                    (ratio, ratio)
                } else {
                    (lo.min(ratio), hi.max(ratio))
                };
            }
            Outcome::Read(error) | Outcome::Damped(error) => {
                s.read[d] += 1;
                s.read_by_magnitude[m] += 1;
                for (k, j) in [0, 2, 3].into_iter().enumerate() {
                    let deflection = (c.truth.q[j] - c.pose[j]).abs();
                    s.largest_deflection_rad[k] = s.largest_deflection_rad[k].max(deflection);
                }
                if let Outcome::Damped(_) = o {
                    s.damped.push(error);
                    assert!(e.hand_force_n.norm() <= c.truth.f.norm() * (1.0 + 1e-12));
                    assert!(e.hand_force_n.dot(&c.truth.f) > 0.0);
                    continue;
                }
                s.worst_undamped = s.worst_undamped.max(error);
                s.worst[d] = s.worst[d].max(error);
                if c.magnitude_n <= 10.0 {
                    s.worst_small[d] = s.worst_small[d].max(error);
                }
                s.worst_by_magnitude[m] = s.worst_by_magnitude[m].max(error);
                let est = estimator_for(c.left, &c.pose, mode);
                let poses = est.model().forward(&c.truth.q).unwrap();
                let u = (poses.hand_position_m() - poses.joint_origin_m(1)).normalize();
                let saturation_n = est.k_a() * (0.5 - est.reference_arm_length_m());
                if c.truth.q[2].abs() < 0.02 {
                    s.largest_axial_of_saturation = s
                        .largest_axial_of_saturation
                        .max(e.axial_force_n.dot(&u) / saturation_n);
                }
                s.largest_ratio = s
                    .largest_ratio
                    .max(e.hand_force_n.norm() / c.truth.f.norm());
                if c.left && c.pose == HOME {
                    s.home[d][m] = Some(error);
                    s.home_ratio[d][m] = Some(e.hand_force_n.norm() / c.truth.f.norm());
                    let estimate = e.planar.force_n();
                    let truth = c.truth.f.xy();
                    let cos = (e.planar.fx_n * truth.x + e.planar.fy_n * truth.y)
                        / (estimate * truth.norm());
                    s.home_planar_angle_deg[d][m] = Some(cos.clamp(-1.0, 1.0).acos().to_degrees());
                }
            }
            Outcome::AtLimit => {
                s.at_limit[d] += 1;
                if c.left && c.pose == HOME {
                    s.home[d][m] = Some(f64::NAN);
                }
                assert!(
                    within_limit_margin(c.left, &c.truth.q),
                    "{mode:?}: flagged at a limit, but no joint is near one: {c:?}"
                );
            }
            Outcome::Singular(reason) => {
                panic!("{mode:?}: singular at a working pose: {reason:?} {c:?}")
            }
        }
    }
    s
}

#[test]
fn exact_modes_recover_every_force_of_the_working_grid() {
    // The brief's grid: home and the working poses (tilt −1.2..0.3, elbow 0.4..1.4, pan
    // ±0.5), 26 directions, 2 N to 60 N, with the real stiffnesses (roll included) and the
    // springs deflected as far as the pull takes them.
    for mode in [EstimatorMode::ExactAxial, EstimatorMode::ExactLeastSquares] {
        let s = mode_stats(mode);
        let cases: usize = s.cases_by_magnitude.iter().sum();
        let read: usize = s.read.iter().sum();
        eprintln!(
            "{mode:?}: {read} of {cases} grid cases read ({:?} of {:?} by magnitude), worst relative error {:.1e} ({} damped, worst {:.1e}); largest deflections read (pan, roll, elbow) {:.2?} rad; read past stops: {} of {} with one stiff joint on a stop, {} of {} with two",
            s.read_by_magnitude,
            s.cases_by_magnitude,
            s.worst_undamped,
            s.damped.len(),
            s.damped.iter().copied().fold(0.0, f64::max),
            s.largest_deflection_rad,
            s.read_past_stops[1],
            s.stop_cases[1],
            s.read_past_stops[2],
            s.stop_cases[2],
        );
        // Damped estimates (least squares within 2 cm of a singularity) are checked in
        // `mode_stats`; everything else is exact.
        assert!(
            s.worst_undamped < EXACT_RELATIVE_BOUND,
            "{mode:?}: {:e}",
            s.worst_undamped
        );
        // Measured: none in the closed form; 38 in least squares, most of them read past a
        // stop with two springs left, whose system is worse conditioned than three.
        assert!(s.damped.len() <= 45, "{mode:?}: {} damped", s.damped.len());
        // Reading past a stop: with one stiff joint on a stop, least squares reads measured
        // 94 % of the cases (1,777 of 1,884), the closed form 76 % (1,436: those with the roll
        // on its stop); with two, neither can (one spring left, or the closed form's own).
        let share = |m: usize| s.read_past_stops[m] as f64 / s.stop_cases[m].max(1) as f64;
        let least = match mode {
            EstimatorMode::ExactLeastSquares => 0.9,
            _ => 0.7,
        };
        assert!(s.stop_cases[1] > 1000, "{:?}", s.stop_cases);
        assert!(
            share(1) > least,
            "{mode:?}: {:?} of {:?}",
            s.read_past_stops,
            s.stop_cases
        );
        assert_eq!(s.read_past_stops[2], 0);
        eprintln!(
            "{mode:?}: saturated readings {:?} of {:?} (by stiff joints on stops), planar angle to the truth up to {:.1} deg, |f_xy| read at {:.3?} of the truth",
            s.saturated, s.stop_cases, s.saturated_worst_planar_angle_deg, s.saturated_planar_ratio
        );
        // The saturated reading (least squares only): measured for every case with two stiff
        // joints on stops (1,761) and 96 with one it could not read past, its planar force
        // at most 58.2° from the truth's and 0.28–1.0 of its size (never more, checked in
        // `mode_stats` per case).
        if mode == EstimatorMode::ExactLeastSquares {
            assert_eq!(s.saturated[2], s.stop_cases[2], "{:?}", s.saturated);
            assert!(s.saturated_worst_planar_angle_deg < 60.0);
            assert!(
                s.saturated_planar_ratio.0 > 0.25,
                "{:?}",
                s.saturated_planar_ratio
            );
        } else {
            assert_eq!(s.saturated, [0; 3]);
        }
        // Coverage: most of the grid is read, and half of the 60 N pulls (the others put a
        // spring on its stop), with big deflections.
        assert!(read * 100 > cases * 80, "{mode:?}: {read} of {cases}");
        assert!(s.read_by_magnitude[5] * 100 > s.cases_by_magnitude[5] * 50);
        assert!(
            s.largest_deflection_rad.iter().all(|&d| d > 0.5),
            "{:?}",
            s.largest_deflection_rad
        );
    }
}

/// Paper mode's worst relative error `|f̂ − f| / |f|` over the grid, per magnitude of
/// [`MAGNITUDES_N`], measured (see docs/ESTIMATOR.md), each bound a little above: it is
/// the virtual spring's scale (`k_A m² / k3 ≈ 0.36` at home, falling as the elbow bends or
/// straightens) and its saturation at `k_A (L2 + L3 − l_A,ref)`, so the estimate keeps only
/// a few percent of a strong pull along an arm held down or up.
const PAPER_WORST_BY_MAGNITUDE: [f64; 6] = [0.94, 0.945, 0.955, 0.966, 0.98, 0.987];

/// Paper mode's largest `|f̂| / |f|` over the grid: measured 1.26. Not every reading is low:
/// pushing an arm whose elbow is bent past about 1.65 rad makes `k_A e_A² / k_elbow` exceed 1.
const PAPER_LARGEST_RATIO: f64 = 1.27;

/// Paper mode's worst relative error on a pure side pull (left or right) at home, up to
/// 10 N: measured 0.33 (the printed method, with `f_S ∥ Z3` and the side force's elbow
/// deflection read as a stretch, was at 0.59). What remains is the axial part a side pull
/// gets once it has swung the pan, read at the virtual spring's scale.
const PAPER_SIDE_PULL_AT_HOME: f64 = 0.335;

#[test]
fn paper_mode_errors_over_the_working_grid_stay_at_their_measured_level() {
    let s = mode_stats(EstimatorMode::Paper);
    eprintln!(
        "Paper: worst relative error by magnitude {:.3?}",
        s.worst_by_magnitude
    );
    for (m, (&worst, &bound)) in s
        .worst_by_magnitude
        .iter()
        .zip(&PAPER_WORST_BY_MAGNITUDE)
        .enumerate()
    {
        assert!(worst < bound, "{} N: {worst} >= {bound}", MAGNITUDES_N[m]);
    }
    // Saturation: the arm cannot stretch past its reach, so with the roll at rest no pull
    // reads more than k_A (L2 + L3 − l_A,ref), 7.5 N at home. (With the roll deflected the
    // side force's share of the elbow's bend is taken out first, which can add to it.)
    let forward_at_home: Vec<f64> = s.home_ratio[0]
        .iter()
        .map(|r| r.unwrap_or(f64::NAN))
        .collect();
    eprintln!(
        "Paper: largest axial pull read with the roll at rest {:.3} of k_A (L2 + L3 − l_A,ref); largest |f̂| / |f| {:.3}; forward pull at home read at {forward_at_home:.3?} of its size (2..60 N)",
        s.largest_axial_of_saturation, s.largest_ratio
    );
    assert!(s.largest_axial_of_saturation <= 1.0);
    assert!(s.largest_ratio < PAPER_LARGEST_RATIO, "{}", s.largest_ratio);
    assert!(
        forward_at_home.windows(2).all(|w| w[1] < w[0]),
        "{forward_at_home:?}"
    );
    let side = [2, 3]
        .iter()
        .flat_map(|&d| s.home[d][..3].iter().flatten().copied())
        .fold(0.0, f64::max);
    eprintln!("Paper: side pulls at home up to 10 N, worst relative error {side:.3}");
    assert!(side < PAPER_SIDE_PULL_AT_HOME, "{side}");
    // Paper mode refuses every pose with a joint on a stop; the exact modes read past some
    // (least squares more than the closed form), so they refuse fewer, in every direction.
    let axial = mode_stats(EstimatorMode::ExactAxial);
    let ls = mode_stats(EstimatorMode::ExactLeastSquares);
    for d in 0..DIRECTIONS.len() {
        assert!(ls.at_limit[d] <= axial.at_limit[d] && axial.at_limit[d] <= s.at_limit[d]);
    }
    assert_eq!(s.read_past_stops, [0; 3]);
    eprintln!(
        "flagged at a limit: paper {}, exact axial {}, least squares {} of {} grid cases",
        s.at_limit.iter().sum::<usize>(),
        axial.at_limit.iter().sum::<usize>(),
        ls.at_limit.iter().sum::<usize>(),
        grid().cases.len()
    );
    // The table of docs/ESTIMATOR.md.
    let cell = |v: Option<f64>| match v {
        Some(v) if v.is_nan() => "limit".to_string(),
        Some(v) => format!("{v:.2}"),
        None => "–".to_string(),
    };
    eprintln!(
        "| direction | read | at a limit | paper ≤ 10 N | paper ≤ 60 N | paper at home 2 / 10 / 60 N | exact axial | least squares |"
    );
    eprintln!("|---|---|---|---|---|---|---|---|");
    for (d, (name, _)) in DIRECTIONS.iter().enumerate() {
        let home = if s.home[d].iter().all(Option::is_none) {
            "not admissible".to_string()
        } else {
            format!(
                "{} / {} / {}",
                cell(s.home[d][0]),
                cell(s.home[d][2]),
                cell(s.home[d][5])
            )
        };
        eprintln!(
            "| {name} | {} | {} | {:.2} | {:.2} | {home} | {:.0e} | {:.0e} |",
            s.read[d], s.at_limit[d], s.worst_small[d], s.worst[d], axial.worst[d], ls.worst[d]
        );
    }
    eprintln!("| direction (paper, home) | planar direction error at 2 / 10 / 60 N |");
    eprintln!("|---|---|");
    for (d, (name, v)) in DIRECTIONS.iter().enumerate() {
        if v[2] != 0.0 {
            continue;
        }
        let deg = |v: Option<f64>| v.map_or_else(|| "limit".to_string(), |v| format!("{v:.0}°"));
        let a = s.home_planar_angle_deg[d];
        eprintln!("| {name} | {} / {} / {} |", deg(a[0]), deg(a[2]), deg(a[5]));
    }
}

#[test]
fn paper_mode_reads_a_side_pull_as_if_the_roll_were_stiff() {
    // The paper keeps the roll "stiff so that both tilt axes stay parallel". With Table II's
    // 5 N·m/rad it is not, and the printed method read a 10 N side pull at home as
    // (−4.2, 7.0) N: the side force bends the rolled elbow, which it took for a push along
    // the arm. A side pull that has swung the pan does have a true axial part (the arm turns
    // toward the pull); paper mode must read it at the virtual spring's scale (about 0.35 at
    // home, `paper_mode_scale_matches_the_documented_ratio`) whatever the roll stiffness, and
    // the side part nearly right.
    for left in [true, false] {
        for magnitude in [2.0, 5.0, 10.0] {
            let mut ratios = [0.0; 2];
            for (k, roll_k) in [5.0, 500.0].into_iter().enumerate() {
                let arm = TruthArm::irl1(left).with_roll_stiffness(roll_k);
                let side = if left { 1.0 } else { -1.0 };
                let t = arm.equilibrium(
                    TiltHold::Held(HOME[1]),
                    Vector3::new(0.0, side * magnitude, 0.0),
                );
                let mut est = irl1(left);
                est.set_stiffness(2, roll_k).unwrap();
                let e = est.estimate(&t.q).unwrap();
                assert!(e.is_valid());
                // The truth's own decomposition: along r_2H and the rest.
                let poses = arm.model.forward(&t.q).unwrap();
                let u = (poses.hand_position_m() - poses.joint_origin_m(1)).normalize();
                let (axial, side_part) = (t.f.dot(&u), t.f - u * t.f.dot(&u));
                ratios[k] = e.axial_force_n.dot(&u) / axial;
                let side_error = (e.side_force_n - side_part).norm() / t.f.norm();
                eprintln!(
                    "paper, {magnitude} N side pull (left {left}, roll {roll_k} N·m/rad): roll {:+.3} rad, axial part {axial:.2} N read at {:.3}, side part off by {side_error:.3} of |f|, |f̂ − f| / |f| = {:.3}",
                    t.q[2],
                    ratios[k],
                    relative_error(&e.hand_force_n, &t.f)
                );
                assert!((0.3..0.37).contains(&ratios[k]), "{ratios:?}");
                assert!(side_error < 0.05, "{side_error}");
                if k == 0 {
                    // The real roll does deflect: about 0.035 rad per newton.
                    assert!(t.q[2].abs() > 0.03 * magnitude, "{:?}", t.q);
                }
            }
            assert!((ratios[0] - ratios[1]).abs() < 0.04, "{ratios:?}");
        }
    }
}

#[test]
fn ground_truth_agrees_with_the_fixed_point_settle() {
    // Two independent equilibrium solvers: Newton with stops here, the fixed-point iteration
    // `q = q_ref + J_v(q)ᵀ f / k` of `settle` (and of the guide's `pose_under_pull`), where
    // the latter converges (moderate pulls).
    for left in [true, false] {
        let est = irl1(left);
        let arm = TruthArm::irl1(left);
        for tilt in [HOME[1], -1.0, 0.3] {
            for v in [
                Vector3::new(5.0, 0.0, 0.0),
                Vector3::new(0.0, 4.0, 0.0),
                Vector3::new(-3.0, -3.0, 2.0),
            ] {
                let (q, f) = settle(&est, tilt, pull(v));
                let t = arm.equilibrium(TiltHold::Held(tilt), v);
                let dq = q
                    .iter()
                    .zip(&t.q)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max);
                assert!(dq < 1e-10, "{left} {tilt} {v:?}: {dq:e}");
                // `settle` applies the raw admissible part; the truth too, without scaling.
                assert!((f - t.f).norm() < 1e-9);
                assert!(!t.any_on_stop());
            }
        }
    }
}

#[test]
fn strong_pulls_put_springs_on_their_stops_paper_mode_refuses_and_the_exact_modes_read_past_one() {
    // Pushing an arm back along itself beats the pan spring past about k_pan / l_A ≈ 22 N:
    // the arm swings out sideways (a strut buckling) onto the pan stop, and the roll onto its
    // own. A 60 N pull across an arm already panned 0.5 rad that way takes the pan to its
    // stop; a strong pull back and to the side of the left arm (a one-handed guide turning
    // the robot toward that arm) rolls the upper arm onto its stop. A spring on a stop no
    // longer measures its share of the load: paper mode refuses the pose, naming a joint on
    // its stop; the exact modes leave that joint's equation out and read the others, exactly,
    // while enough are left (least squares: two springs off their stops; the closed form: its
    // pan and elbow). Otherwise the closed form refuses it, and least squares gives the
    // springs' saturated reading: the pull's way (the planar force within 20° of it) and
    // less than it, so the robot still follows a person pulling it hard back.
    let cases = [
        (true, HOME, Vector3::new(-40.0, 0.0, 0.0)),
        (false, HOME, Vector3::new(-40.0, 0.0, 0.0)),
        (true, [-0.5, -0.45, 0.0, 0.9], Vector3::new(0.0, -60.0, 0.0)),
        (true, HOME, Vector3::new(-30.0, 30.0, 0.0)),
        (true, HOME, Vector3::new(-25.0, 40.0, 0.0)),
        (false, HOME, Vector3::new(-25.0, -40.0, 0.0)),
    ];
    let (mut read, mut refused, mut saturated) = ([0; 3], [0; 3], 0);
    for (left, pose, v) in cases {
        let arm = TruthArm::irl1(left).with_reference(&pose);
        let t = arm.equilibrium(TiltHold::Held(pose[1]), v);
        assert!(t.any_on_stop(), "{left} {v:?}: {t:?}");
        assert!(!t.on_stop[1], "the tilt is held");
        let stiff_on_stops: Vec<usize> = [0, 2, 3].into_iter().filter(|&j| t.on_stop[j]).collect();
        for (m, mode) in MODES.into_iter().enumerate() {
            let e = estimator_for(left, &pose, mode).estimate(&t.q).unwrap();
            let can_read = match mode {
                EstimatorMode::Paper => false,
                EstimatorMode::ExactAxial => stiff_on_stops == [2],
                EstimatorMode::ExactLeastSquares => stiff_on_stops.len() == 1,
            };
            if can_read {
                assert!(e.is_valid(), "{mode:?}: {:?} for {t:?}", e.validity);
                let error = relative_error(&e.hand_force_n, &t.f);
                assert!(error < EXACT_RELATIVE_BOUND, "{mode:?}: {error:e}");
                for &j in &stiff_on_stops {
                    assert!(e.conditioning.read_past_stops.contains(j));
                }
                read[m] += 1;
            } else if mode == EstimatorMode::ExactLeastSquares {
                assert!(e.is_valid(), "{mode:?}: {:?} for {t:?}", e.validity);
                assert_eq!(
                    e.conditioning.saturated_stops.iter().collect::<Vec<_>>(),
                    stiff_on_stops
                );
                assert!(e.conditioning.read_past_stops.is_empty());
                let (estimate, truth) = (e.hand_force_n.xy(), t.f.xy());
                let angle = (estimate.dot(&truth) / (estimate.norm() * truth.norm()))
                    .clamp(-1.0, 1.0)
                    .acos()
                    .to_degrees();
                let ratio = estimate.norm() / truth.norm();
                eprintln!(
                    "  saturated: {:.1?}, {angle:.1}°, {ratio:.2} of the pull",
                    e.hand_force_n
                );
                assert!(
                    angle < 20.0 && ratio < 1.0 && ratio > 0.5,
                    "{angle} {ratio}"
                );
                saturated += 1;
            } else {
                let Some(InvalidReason::JointAtLimit {
                    joint, limit_rad, ..
                }) = e.invalid_reason()
                else {
                    panic!("{mode:?}: {:?} for {t:?}", e.validity)
                };
                assert!(
                    t.on_stop[joint] && t.q[joint] == limit_rad,
                    "{mode:?}: joint {joint}"
                );
                assert_eq!(e.hand_force_n, Vector3::zeros());
                assert!(e.conditioning.read_past_stops.is_empty());
                refused[m] += 1;
            }
        }
        eprintln!("{v:?} at {pose:?}: on stops {:?}, q {:.3?}", t.on_stop, t.q);
    }
    // Every branch is exercised: each exact mode reads past a stop and refuses a pose.
    eprintln!(
        "read {read:?}, refused {refused:?} (paper, exact axial, least squares), saturated {saturated}"
    );
    assert_eq!(read[0], 0);
    assert!(read[1] > 0 && read[2] > read[1] && refused[1] > 0 && refused[2] == 0);
    assert!(saturated > 0);
}

#[test]
fn a_joint_merely_resting_on_its_stop_under_a_force_that_would_lift_it_off_is_not_read_past() {
    // The left arm with its roll on the lower stop (−0.8 rad, spring at rest 0: the spring
    // reads k_roll · (−0.8) = −4 N·m), pan and elbow balancing a side pull exactly. A stop
    // can only push the joint back into its range: at the lower stop the hand's roll torque
    // J_rollᵀ f must be at most the spring's reading (the stop carries the rest). Under a
    // pull that presses the roll into its stop (−6 N·m) the exact modes read the force; under
    // one that would need the stop to pull (−2 N·m: the spring alone would lift the roll off
    // the stop) the arm cannot be resting there, and the estimate is refused.
    let q = [0.3, -0.45, -0.8, 1.0];
    let est = irl1(true);
    let unit = admissible(&est, &q, Vector3::new(0.0, 1.0, 0.0)).normalize();
    let roll_per_n = joint_torques(&est, &q, &unit)[2];
    assert!(roll_per_n.abs() > 0.05, "{roll_per_n}");
    for (roll_torque_nm, holds) in [(-6.0, true), (-4.3, true), (-2.0, false), (1.0, false)] {
        let f = unit * (roll_torque_nm / roll_per_n);
        let mut reference = equilibrium_reference(&est, &q, &f);
        reference[2] = 0.0;
        for mode in MODES {
            let mut e = est.clone();
            e.set_mode(mode);
            e.set_reference_rad(&reference).unwrap();
            let r = e.estimate(&q).unwrap();
            if holds && mode != EstimatorMode::Paper {
                assert!(r.is_valid(), "{mode:?} {roll_torque_nm}: {:?}", r.validity);
                assert!(relative_error(&r.hand_force_n, &f) < EXACT_RELATIVE_BOUND);
                assert!(r.conditioning.read_past_stops.contains(2));
            } else {
                assert!(
                    matches!(
                        r.invalid_reason(),
                        Some(InvalidReason::JointAtLimit { joint: 2, limit_rad, .. }) if limit_rad == -0.8
                    ),
                    "{mode:?} {roll_torque_nm}: {:?}",
                    r.validity
                );
                assert_eq!(r.hand_force_n, Vector3::zeros());
            }
        }
    }
}

#[test]
fn an_arm_on_its_tilt_stop_yields_an_invalid_estimate() {
    // The free tilt turns under any moment; pushed down (or pulled up and back) it comes to
    // rest on a stop, which then takes the moment the springs would need: the full force
    // loads them, not its admissible part, and no admissible hand force fits the readings
    // (the least-squares residual shows it). Before the limit rule the estimator read such a
    // pose as a spring: 71 N for a 26 N push (least squares), 67 N (exact axial).
    for (left, v, stop) in [
        (true, Vector3::new(0.0, 0.0, -20.0), -1.4),
        (true, Vector3::new(0.0, 6.0, -25.0), -1.4),
        (false, Vector3::new(5.0, -5.0, -20.0), -1.4),
        (true, Vector3::new(-20.0, 6.0, 20.0), 1.6),
        (false, Vector3::new(-15.0, 0.0, 10.0), 1.6),
    ] {
        let arm = TruthArm::irl1(left);
        let t = arm.settle_free_tilt(HOME[1], v);
        assert_eq!(t.q[1], stop, "{v:?}: the arm came to rest at {:?}", t.q);
        assert!(t.on_stop[1]);
        // The stop presses back: the pull's moment drives the tilt into it.
        assert!(
            t.tilt_moment_nm * stop.signum() > 0.5,
            "{}",
            t.tilt_moment_nm
        );
        for mode in MODES {
            let e = estimator_for(left, &HOME, mode).estimate(&t.q).unwrap();
            assert!(
                matches!(
                    e.invalid_reason(),
                    Some(InvalidReason::JointAtLimit { joint: 1, role: JointRole::Tilt, limit_rad, .. })
                        if limit_rad == stop
                ),
                "{mode:?}: {:?}",
                e.validity
            );
            assert_eq!(e.hand_force_n, Vector3::zeros());
            assert_eq!(e.planar, PlanarWrench::ZERO);
            if let Some(ls) = e.conditioning.least_squares {
                eprintln!(
                    "{v:?} on the tilt stop {stop}: least-squares residual {:.3} N·m",
                    ls.residual_nm
                );
                assert!(ls.residual_nm > 0.05, "{ls:?}");
            }
        }
    }
}

#[test]
fn raising_the_arm_by_its_gripper_rests_short_of_the_stop_and_reads_right() {
    // Issue 11's lift: 25 N up and 6 N outward on the left gripper. Statically the free tilt
    // swings up until the arm lines up with the pull (tilt ≈ 1.29 rad, the arm in the
    // vertical plane through the pan axis), short of the 1.6 rad stop. There the pan spring
    // sees nothing (`p_S = 0`: pan axis, arm and force in one plane), so paper mode and the
    // pan-and-elbow closed form refuse it; least squares reads it through the roll and the
    // elbow.
    let arm = TruthArm::irl1(true);
    let t = arm.settle_free_tilt(HOME[1], Vector3::new(0.0, 6.0, 25.0));
    assert!(!t.any_on_stop(), "{t:?}");
    assert!((1.2..1.4).contains(&t.q[1]), "{:?}", t.q);
    for mode in [EstimatorMode::Paper, EstimatorMode::ExactAxial] {
        let e = estimator_for(true, &HOME, mode).estimate(&t.q).unwrap();
        assert!(
            matches!(e.invalid_reason(), Some(InvalidReason::PanMomentArmTooSmall { moment_arm_m }) if moment_arm_m.abs() < 1e-12),
            "{mode:?}: {:?}",
            e.validity
        );
    }
    let e = estimator_for(true, &HOME, EstimatorMode::ExactLeastSquares)
        .estimate(&t.q)
        .unwrap();
    assert!(e.is_valid());
    eprintln!(
        "lift: rests at tilt {:.3} rad; least squares reads {:.2?} N for {:.2?} N",
        t.q[1],
        e.hand_force_n.as_slice(),
        t.f.as_slice()
    );
    assert!(relative_error(&e.hand_force_n, &t.f) < EXACT_RELATIVE_BOUND);
    // Held at its stop by the same pull (it pressed further up and back), it is refused.
    let on_stop = arm.equilibrium(TiltHold::Fixed(1.6), Vector3::new(-20.0, 6.0, 25.0));
    assert!(on_stop.tilt_moment_nm > 0.0);
    for mode in MODES {
        let e = estimator_for(true, &HOME, mode)
            .estimate(&on_stop.q)
            .unwrap();
        assert!(matches!(
            e.invalid_reason(),
            Some(InvalidReason::JointAtLimit { joint: 1, .. })
        ));
    }
}

#[test]
fn joints_within_their_margin_of_a_limit_are_at_the_limit() {
    let t = EstimatorThresholds::default();
    for mode in MODES {
        let mut est = irl1(true);
        est.set_mode(mode);
        // Tilt: free, so within 0.02 rad of a stop counts.
        for (tilt, at_limit) in [
            (1.6, true),
            (1.6 - 0.5 * t.tilt_limit_margin_rad, true),
            (1.6 - 2.0 * t.tilt_limit_margin_rad, false),
            (1.7, true),
            (-1.4 + 0.5 * t.tilt_limit_margin_rad, true),
            (-1.4 + 2.0 * t.tilt_limit_margin_rad, false),
        ] {
            let e = est.estimate(&[0.05, tilt, 0.0, 0.9]).unwrap();
            let flagged = matches!(
                e.invalid_reason(),
                Some(InvalidReason::JointAtLimit { joint: 1, .. })
            );
            assert_eq!(flagged, at_limit, "{mode:?}: tilt {tilt} {:?}", e.validity);
        }
        // Stiff joints: within 0.01 rad.
        for (joint, value, at_limit) in [
            (0, 1.2 - 0.5 * t.joint_limit_margin_rad, true),
            (0, 1.2 - 2.0 * t.joint_limit_margin_rad, false),
            (2, -0.8, true),
            (2, -0.85, true),
            (2, -0.8 + 2.0 * t.joint_limit_margin_rad, false),
            (3, 2.2 - 0.5 * t.joint_limit_margin_rad, true),
            (3, 2.2 - 2.0 * t.joint_limit_margin_rad, false),
        ] {
            let mut q = [0.05, -0.45, 0.0, 0.9];
            q[joint] = value;
            let e = est.estimate(&q).unwrap();
            let flagged = matches!(e.invalid_reason(), Some(InvalidReason::JointAtLimit { joint: j, .. }) if j == joint);
            assert_eq!(
                flagged, at_limit,
                "{mode:?}: joint {joint} at {value}: {:?}",
                e.validity
            );
            if flagged {
                assert_eq!(e.hand_force_n, Vector3::zeros());
                // The pan torque still goes to guidance (on-the-spot rotation): the pan
                // spring's 10 N·m/rad times its deflection from rest.
                let input = e.guidance_input();
                assert!(input.valid && input.wrench == PlanarWrench::ZERO);
                assert!((input.pan_torque_nm - 10.0 * q[0]).abs() < 1e-12);
            }
        }
        // Zero margins: only a joint at or past its limit counts.
        est.set_thresholds(EstimatorThresholds {
            tilt_limit_margin_rad: 0.0,
            joint_limit_margin_rad: 0.0,
            ..t
        })
        .unwrap();
        assert!(est.estimate(&[0.05, 1.59, 0.0, 0.9]).unwrap().is_valid());
        assert!(!est.estimate(&[0.05, 1.6, 0.0, 0.9]).unwrap().is_valid());
        assert_eq!(est.joint_limits_rad(1), Some((-1.4, 1.6)));
        assert_eq!(est.joint_limits_rad(4), None);
    }
}

#[test]
fn a_saturated_reading_needs_every_spring_on_its_stop_to_lean_on_it() {
    // Pan and roll both on their stops, the elbow at rest: one spring left, the saturated
    // reading. With the rest angles inside the range both springs lean on their stops (the
    // pan's 12 N·m outward, the roll's 4 N·m down) and the reading presses both joints
    // into them: valid. With the pan's rest angle on its stop (an arm resting there, the
    // spring carrying nothing) the pan does not lean on it and nothing says a hand holds
    // it there: refused, naming the pan.
    let q = [1.2, -0.45, -0.8, 0.9];
    let est = estimator_for(true, &HOME, EstimatorMode::ExactLeastSquares);
    let e = est.estimate(&q).unwrap();
    assert!(e.is_valid(), "{:?}", e.validity);
    assert_eq!(
        e.conditioning.saturated_stops.iter().collect::<Vec<_>>(),
        [0, 2]
    );
    let mut rest_on_stop = est.clone();
    rest_on_stop
        .set_reference_rad(&[1.2, -0.45, 0.0, 0.9])
        .unwrap();
    let e = rest_on_stop.estimate(&q).unwrap();
    assert!(
        matches!(
            e.invalid_reason(),
            Some(InvalidReason::JointAtLimit { joint: 0, .. })
        ),
        "{:?}",
        e.validity
    );
    assert_eq!(e.hand_force_n, Vector3::zeros());
    assert!(e.conditioning.saturated_stops.is_empty());
}

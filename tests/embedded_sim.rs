//! The full node pipeline in one process (`handguide sim`): simulator + arm + guide + base,
//! each on its own loopback Zenoh session, CAN through the tunnel, lockstep. Mirrors
//! sim/tests/doorway.rs, which checks the same behaviour with the built-in controller.

#![allow(missing_docs, clippy::unwrap_used)]

use handguide::embedded::{EmbeddedOptions, run_embedded};
use handguide_sim::runner::{RunSummary, Runner};
use handguide_sim::scenario::Scenario;

async fn run(scenario: &str, ns: &str, seed: Option<u64>) -> RunSummary {
    let run = run_embedded(EmbeddedOptions {
        scenario: scenario.into(),
        seed,
        realtime: false,
        namespace: ns.into(),
    })
    .await
    .unwrap();
    eprintln!(
        "{scenario}: {:.2} s simulated in {:.2} s wall (RTF {:.2})",
        run.summary.duration_s,
        run.wall_s,
        run.real_time_factor()
    );
    run.summary
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn equal_pulls_go_straight_through_the_nodes() {
    let s = run("pull-both-forward", "hgemb1", None).await;
    assert!(s.completed);
    assert!(s.final_pose.x_m > 0.2, "{}", s.to_text());
    assert!(s.final_pose.y_m.abs() < 0.01, "{}", s.to_text());
    assert!(s.final_pose.yaw_rad.abs() < 0.01, "{}", s.to_text());

    // The force metrics (RunSummary docs). The script: 8 N on each gripper during
    // [0.5, 4.5) s of a 5 s run, so F(t) = max over the grippers = 8 N for 4000 of the 5000
    // steps after the start: peak 8 N, mean 8 × 4000 / 5000 = 6.4 N (± one step).
    let text = s.to_text();
    assert!((s.peak_force_n - 8.0).abs() < 1e-9, "{text}");
    let mean_n = 8.0 * 4000.0 / 5000.0;
    assert!(
        (s.mean_force_n - mean_n).abs() <= 8.0 / 5000.0 + 1e-9,
        "{text}"
    );
    assert!(
        s.mean_force_n > 0.0 && s.mean_force_n <= s.peak_force_n,
        "{text}"
    );

    // The estimate comes from the guide node's arm_wrench messages. The paper estimator
    // reads an axial pull at k_A m² / k3 of its size: 0.355 at the home elbow angle
    // (handguide_control::estimator, "Scale of the paper's virtual spring"); a forward pull
    // straightens the elbow a little (smaller ratio) and the arm rings when the force steps
    // on (larger transient), so the peak must lie in [0.2, 0.45] × 8 N: not zero,
    // and nowhere near the applied force.
    let ratio = s.peak_estimated_force_n / s.peak_force_n;
    assert!(
        (0.2..=0.45).contains(&ratio),
        "estimated/applied = {ratio}\n{text}"
    );
    // The same plants and estimator without the nodes (the built-in runner) agree closely.
    let scenario = Scenario::builtin("pull-both-forward").unwrap();
    let builtin = Runner::new(&scenario).unwrap().run();
    assert_eq!(builtin.peak_force_n, s.peak_force_n);
    assert_eq!(builtin.mean_force_n, s.mean_force_n);
    eprintln!(
        "forces: peak {} N, mean {} N, estimated peak {} N (built-in runner {} N)",
        s.peak_force_n, s.mean_force_n, s.peak_estimated_force_n, builtin.peak_estimated_force_n
    );
    let rel = (s.peak_estimated_force_n - builtin.peak_estimated_force_n).abs()
        / builtin.peak_estimated_force_n;
    assert!(
        rel < 0.05,
        "nodes {} N vs built-in {} N",
        s.peak_estimated_force_n,
        builtin.peak_estimated_force_n
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn one_arm_turns_like_a_cart_through_the_nodes() {
    let left = run("pull-left-forward", "hgemb2", None).await;
    assert!(left.final_pose.x_m > 0.1, "{}", left.to_text());
    assert!(left.final_pose.yaw_rad < -0.05, "{}", left.to_text());
    let right = run("pull-right-forward", "hgemb2", None).await;
    assert!(right.final_pose.x_m > 0.1, "{}", right.to_text());
    assert!(right.final_pose.yaw_rad > 0.05, "{}", right.to_text());
    // Mirror images (the pipeline is deterministic and symmetric).
    assert!((left.final_pose.yaw_rad + right.final_pose.yaw_rad).abs() < 1e-3);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_sideways_pull_stays_in_the_icr_zone_through_the_nodes() {
    let s = run("pull-sideways", "hgemb3", None).await;
    let p = s.final_pose;
    assert!(p.y_m.abs() > 0.02, "{}", s.to_text());
    assert!(p.y_m.abs() <= p.x_m.abs() + 0.02, "{}", s.to_text());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn lockstep_is_deterministic() {
    let a = run("pull-left-forward", "hgemb4", Some(3)).await;
    let b = run("pull-left-forward", "hgemb4", Some(3)).await;
    assert_eq!(a, b, "{}\n---\n{}", a.to_text(), b.to_text());
}

/// The README's main job. Slow in the debug profile (~80 s); run with `--ignored` or in
/// release (`cargo test --release --test embedded_sim -- --ignored`).
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
#[ignore]
async fn the_doorway_completes_through_the_nodes() {
    let s = run("doorway", "hgemb5", None).await;
    assert!(s.completed, "{}", s.to_text());
    assert_eq!(s.collisions, 0, "{}", s.to_text());
}

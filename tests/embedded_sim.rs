//! The full node pipeline in one process (`handguide sim`): simulator + arm + guide + base,
//! each on its own loopback Zenoh session, CAN through the tunnel, lockstep. Mirrors
//! sim/tests/doorway.rs, which checks the same behaviour with the built-in controller.

#![allow(missing_docs, clippy::unwrap_used)]

use handguide::embedded::{EmbeddedOptions, run_embedded};
use handguide_sim::runner::RunSummary;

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

//! One control stack: every built-in scenario, at two seeds, through the node cores in
//! process (`handguide_sim::runner::Runner`) and through the real nodes over Zenoh in
//! lockstep (`handguide sim`: the nodes on one Zenoh session, CAN through the tunnel, the
//! teleop node reading the simulated gamepad) gives the same summary, field for field,
//! exactly; so do three of them with every node on its own loopback session, linked over
//! TCP as separate processes are. Any difference is a bug in one of the transports.
//!
//! Each scenario's test also checks what the scenario is for: the main job (the doorway)
//! completes with no collision, a stick turned alone rotates the robot on the spot, equal
//! pulls go straight, one arm turns like a cart, a sideways pull stays in the ICR zone.

#![allow(missing_docs, clippy::unwrap_used)]

use handguide::embedded::{EmbeddedOptions, Sessions, run_embedded};
use handguide_sim::runner::{RunSummary, Runner, Snapshot};
use handguide_sim::scenario::Scenario;

mod support;

/// The seeds every scenario runs at. The tests on one session run on one tokio worker, as
/// `handguide sim` does in lockstep; the one with a session per node on four.
const SEEDS: [u64; 2] = [1, 2];

/// The built-in scenarios the tests below run both ways.
const COVERED: [&str; 11] = [
    "doorway",
    "doorway-gamepad",
    "pull-both-forward",
    "pull-left-forward",
    "pull-right-forward",
    "pull-sideways",
    "pull-diagonal",
    "push-both-back",
    "turn-in-place-stick",
    "let-go",
    "spin-raised-arm",
];

/// A new built-in scenario gets its equality run here, or this fails.
#[test]
fn every_builtin_scenario_runs_both_ways() {
    let mut builtin: Vec<&str> = handguide_sim::scenario::BUILTIN_SCENARIOS
        .iter()
        .map(|(n, _)| *n)
        .collect();
    let mut covered = COVERED.to_vec();
    builtin.sort_unstable();
    covered.sort_unstable();
    assert_eq!(builtin, covered);
}

/// `name` at `seed` both ways, the nodes on one session; panics naming every differing
/// field.
async fn both_ways(name: &str, seed: u64, ns: &str) -> RunSummary {
    both_ways_on(name, seed, ns, Sessions::One).await
}

/// [`both_ways`] with the nodes on `sessions`.
async fn both_ways_on(name: &str, seed: u64, ns: &str, sessions: Sessions) -> RunSummary {
    let scenario = Scenario::builtin(name).unwrap().with_seed(seed).unwrap();
    let in_process = Runner::new(&scenario).unwrap().run();
    let run = run_embedded(EmbeddedOptions {
        scenario: name.into(),
        seed: Some(seed),
        realtime: false,
        namespace: ns.into(),
        sessions,
    })
    .await
    .unwrap();
    eprintln!(
        "{name} seed {seed} ({sessions:?}): {:.2} s simulated, through the nodes in {:.2} s wall (RTF {:.2})",
        run.summary.duration_s,
        run.wall_s,
        run.real_time_factor()
    );
    let a = serde_json::to_value(&in_process).unwrap();
    let b = serde_json::to_value(&run.summary).unwrap();
    let diff = support::differences(&a, &b);
    assert!(
        diff.is_empty() && in_process == run.summary,
        "{name} seed {seed}: in process vs through the nodes differ in\n  {}\n--- in process\n{}\n--- nodes\n{}",
        diff.join("\n  "),
        in_process.to_text(),
        run.summary.to_text()
    );
    run.summary
}

/// Every node on its own session, linked over loopback TCP: the main job, the gamepad's
/// doorway through the teleop node and a one-handed pull give the in-process summaries too.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_session_per_node_gives_the_same_summaries() {
    let s = both_ways_on("doorway", 1, "hgone0", Sessions::PerNode).await;
    assert!(s.completed, "{}", s.to_text());
    both_ways_on("doorway-gamepad", 2, "hgone0", Sessions::PerNode).await;
    both_ways_on("pull-left-forward", 2, "hgone0", Sessions::PerNode).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 1)]
async fn the_main_job_walks_the_doorway_through_the_nodes_as_in_process() {
    for seed in SEEDS {
        let s = both_ways("doorway", seed, "hgone1").await;
        assert!(s.completed, "{}", s.to_text());
        assert_eq!(s.collisions, 0, "{}", s.to_text());
        let regions: Vec<&str> = s.visits.iter().map(|v| v.region.as_str()).collect();
        assert_eq!(regions, ["goal", "return_goal"], "{}", s.to_text());
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 1)]
async fn the_gamepad_doorway_goes_through_the_teleop_node_as_in_process() {
    for seed in SEEDS {
        let s = both_ways("doorway-gamepad", seed, "hgone2").await;
        assert!(s.completed, "{}", s.to_text());
        assert_eq!(s.collisions, 0, "{}", s.to_text());
        assert_eq!(s.peak_force_n, 0.0);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 1)]
async fn scripted_pulls_through_the_nodes_as_in_process() {
    for seed in SEEDS {
        let s = both_ways("pull-both-forward", seed, "hgone3").await;
        assert!(s.final_pose.x_m > 0.2, "{}", s.to_text());
        assert!(s.final_pose.y_m.abs() < 0.01 && s.final_pose.yaw_rad.abs() < 0.01);
        // 8 N on each gripper during [0.5, 4.5) s of 5 s: F(t) = 8 N for 4000 of the 5000
        // steps: peak 8 N, mean 6.4 N (± one step); the guide's (exact) estimate reads the
        // pull at its size, a little above while the arm moves (measured 8.3 N: the static
        // model reads the arm's damping and inertia as force).
        assert!((s.peak_force_n - 8.0).abs() < 1e-9, "{}", s.to_text());
        assert!((s.mean_force_n - 6.4).abs() <= 8.0 / 5000.0 + 1e-9);
        let ratio = s.peak_estimated_force_n / s.peak_force_n;
        assert!((0.95..=1.15).contains(&ratio), "{ratio}\n{}", s.to_text());

        let left = both_ways("pull-left-forward", seed, "hgone3").await;
        let right = both_ways("pull-right-forward", seed, "hgone3").await;
        // One hand pulling straight ahead: straight ahead, as on a leash (one-handed
        // guiding; the paper's full moment is checked in sim/tests/doorway.rs).
        assert!(left.final_pose.x_m > 1.0 && left.final_pose.yaw_rad.abs() < 0.02);
        assert!(right.final_pose.x_m > 1.0 && right.final_pose.yaw_rad.abs() < 0.02);
        assert!((left.final_pose.yaw_rad + right.final_pose.yaw_rad).abs() < 1e-3);

        // Pulled to the left (and yawed by the pulls' moment about the centre; the ICR zone
        // in the body frame is checked step by step in sim/tests/doorway.rs).
        let side = both_ways("pull-sideways", seed, "hgone3").await;
        assert!(side.final_pose.y_m > 0.2, "{}", side.to_text());

        // Pulled diagonally inside the ICR zone: forward, left and turning left (the
        // direction and speed step by step: sim/tests/doorway.rs).
        let diag = both_ways("pull-diagonal", seed, "hgone3").await;
        let p = &diag.final_pose;
        assert!(
            p.x_m > 0.3 && p.y_m > 0.3 && p.yaw_rad > 0.3,
            "{}",
            diag.to_text()
        );
        assert_eq!(diag.reorientation_stops, 0, "{}", diag.to_text());

        // Pushed back, the hands holding the grippers' height: straight back.
        let back = both_ways("push-both-back", seed, "hgone3").await;
        let p = &back.final_pose;
        assert!(p.x_m < -0.8 && p.y_m.abs() < 1e-3 && p.yaw_rad.abs() < 1e-3);
        assert_eq!(back.reorientation_stops, 0, "{}", back.to_text());

        // Let go at 4.5 s: still within 1.5 s and 0.25 m (step by step:
        // sim/tests/doorway.rs). The 8 s run ends 1.69 m straight ahead; the robot at its
        // 0.45 m/s for those 3.5 s more would have gone 1.6 m further.
        // The left arm lifted over the shoulder and pushed round: clockwise on the spot at
        // the spin gain times the push (step by step against the plant's truth:
        // sim/tests/doorway.rs); measured −0.588 rad at the end, the lift's own pull having
        // moved the robot 0.12 m before the arm passed the spin threshold (−0.743 rad
        // before one-handed guiding: the lift's one-hand pull yawed it clockwise too).
        let spin = both_ways("spin-raised-arm", seed, "hgone3").await;
        let p = &spin.final_pose;
        assert!(
            (-0.70..-0.50).contains(&p.yaw_rad) && spin.path_length_m < 0.2,
            "{}",
            spin.to_text()
        );
        assert_eq!(spin.reorientation_stops, 0, "{}", spin.to_text());

        let go = both_ways("let-go", seed, "hgone3").await;
        let p = &go.final_pose;
        assert!(
            (1.5..1.9).contains(&p.x_m) && p.y_m.abs() < 1e-3,
            "{}",
            go.to_text()
        );
    }
}

/// The paper's F710 mapping at half left stick: (0.5 − 0.08) / (1 − 0.08) of the robot's
/// 0.5 rad/s.
const HALF_STICK_YAW_RADPS: f64 = (0.5 - 0.08) / (1.0 - 0.08) * 0.5;

#[tokio::test(flavor = "multi_thread", worker_threads = 1)]
async fn the_gamepad_turns_the_robot_on_the_spot_through_the_nodes() {
    // Through the node cores, watched step by step: once the wheels stand tangential, the
    // base turns at the stick's yaw rate about its own centre (no translation); released,
    // it stops.
    let scenario = Scenario::builtin("turn-in-place-stick").unwrap();
    let mut runner = Runner::new(&scenario).unwrap();
    let (mut turning, mut still) = (0, 0);
    runner.run_with(&mut |s: &Snapshot| {
        let v = s.body_twist.linear_speed_mps();
        assert!(v < 1e-3, "translating at {v} m/s at {} s", s.t_s);
        if (1.5..3.0).contains(&s.t_s) {
            turning += 1;
            assert!(
                (s.body_twist.yaw_radps - HALF_STICK_YAW_RADPS).abs() < 2e-3,
                "yaw rate {} at {} s, the stick asks {HALF_STICK_YAW_RADPS}",
                s.body_twist.yaw_radps,
                s.t_s
            );
        }
        if s.t_s > 3.8 {
            still += 1;
            assert!(s.body_twist.yaw_radps.abs() < 1e-3, "{:?}", s.body_twist);
        }
    });
    assert!(turning > 1000 && still > 100);
    // The same through the teleop and base nodes over Zenoh, at both seeds.
    for seed in SEEDS {
        let s = both_ways("turn-in-place-stick", seed, "hgone4").await;
        assert!(s.path_length_m < 1e-3, "{}", s.to_text());
        let turned = s.final_pose.yaw_rad;
        // 3 s of stick, less the wheels' steering to tangential at the start.
        assert!(
            turned > 2.5 * HALF_STICK_YAW_RADPS && turned < 3.0 * HALF_STICK_YAW_RADPS,
            "{}",
            s.to_text()
        );
    }
}

//! Real-time factor of the doorway scenario through the node cores in process (simulated
//! seconds per wall second), with the per-step cost split between the simulated hardware
//! (people, CAN bus and devices, plants, metrics) and the node cores with their in-process
//! transport.
//!
//! ```text
//! cargo bench -p handguide-sim --bench doorway
//! ```
//!
//! First a full doorway run (guide, both grippers) is timed phase by phase with
//! `Runner::step_timed` and reported on stdout; then criterion measures 1 s of simulated
//! time (1000 physics steps) from the start of the scenario, for both operators.

#![allow(missing_docs)]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Instant;

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use handguide_sim::runner::{Runner, StepTimes};
use handguide_sim::scenario::Scenario;

fn full_run_report(name: &str) {
    let scenario = Scenario::builtin(name).expect("built-in scenario");
    let mut runner = Runner::new(&scenario).expect("runner");
    let mut times = StepTimes::default();
    let wall = Instant::now();
    while runner.step_timed(&mut times) {}
    let wall_s = wall.elapsed().as_secs_f64();
    let summary = runner.summary();
    let total = times.total_ns().max(1) as f64;
    let steps = summary.sim_steps.max(1) as f64;
    println!(
        "{name}: {:.2} s simulated in {:.3} s wall: real-time factor {:.0} \
         ({:.2} us/step; completed {})",
        summary.duration_s,
        wall_s,
        summary.duration_s / wall_s,
        wall_s * 1e6 / steps,
        summary.completed,
    );
    println!(
        "{name}: per-step split: node cores + transport {:.1} %, simulated hardware {:.1} % \
         (nodes/hardware = {:.2})",
        100.0 * times.nodes_ns as f64 / total,
        100.0 * times.hardware_ns as f64 / total,
        times.nodes_ns as f64 / times.hardware_ns.max(1) as f64,
    );
}

fn bench(c: &mut Criterion) {
    full_run_report("doorway");
    full_run_report("doorway-gamepad");
    for name in ["doorway", "doorway-gamepad"] {
        let scenario = Scenario::builtin(name).expect("built-in scenario");
        c.bench_function(&format!("{name}/1s_simulated_1000_steps"), |b| {
            b.iter_batched(
                || Runner::new(&scenario).expect("runner"),
                |mut r| {
                    for _ in 0..1000 {
                        r.step();
                    }
                    r
                },
                BatchSize::LargeInput,
            )
        });
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);

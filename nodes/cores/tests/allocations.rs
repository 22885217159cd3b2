//! Heap allocations per cycle of each node core in steady state, counted by a test
//! allocator: the arm's 1 kHz tick, the guide's 100 Hz step with its two joint states, the
//! base's 100 Hz step with its command and wheel feedback, each fed the bytes and frames
//! the deployed nodes exchange, and the CBOR codec of each hot message.
//!
//! Counted by `allocation-counter`'s allocator (per thread, so tests running side by side
//! never count each other). The target (docs/PERFORMANCE.md, "Allocations") is none in
//! steady state, and it is met: a change that adds an allocation to a core's cycle fails
//! here. The benches print the same counts (`cargo bench -p handguide-cores --bench cycle`).

#![allow(missing_docs, clippy::unwrap_used)]

use handguide_cores::rigs::{ArmRig, BaseRig, GuideRig, codec_round_trips};

/// Allocations (and reallocations) made by `f` on this thread.
fn allocations(f: impl FnOnce()) -> u64 {
    allocation_counter::measure(f).count_total
}

const CYCLES: u64 = 1000;

/// The counter counts: a `Vec` is one allocation, a `String` pushed past its capacity a
/// reallocation, a loop of nothing none.
#[test]
fn the_counter_counts_what_it_should() {
    assert_eq!(allocations(|| drop(std::hint::black_box(vec![1u8; 4]))), 1);
    assert_eq!(
        allocations(|| {
            let mut s = String::with_capacity(1);
            s.push_str("more than one byte");
            std::hint::black_box(s);
        }),
        2
    );
    assert_eq!(allocations(|| std::hint::black_box(())), 0);
}

/// Allocations over [`CYCLES`] calls of `cycle` (a warm rig's), printed per cycle.
fn per_cycles(what: &str, mut cycle: impl FnMut()) -> u64 {
    let n = allocations(|| {
        for _ in 0..CYCLES {
            cycle();
        }
    });
    println!(
        "{what}: {:.2} allocations per cycle",
        n as f64 / CYCLES as f64
    );
    n
}

#[test]
fn arm_tick_allocations_in_steady_state() {
    let mut rig = ArmRig::new();
    rig.warm_up();
    let n = per_cycles("arm, 1 kHz tick (exchange every 5th)", || {
        rig.cycle();
    });
    assert!(rig.commanding(), "the rig never reached steady state");
    assert_eq!(n, 0, "allocations in {CYCLES} ticks");
}

#[test]
fn guide_step_allocations_in_steady_state() {
    let mut rig = GuideRig::new();
    rig.warm_up();
    let n = per_cycles("guide, step with two joint states decoded", || rig.cycle());
    assert!(rig.commanding(), "the rig never reached steady state");
    assert_eq!(n, 0, "allocations in {CYCLES} steps");
}

#[test]
fn base_step_allocations_in_steady_state() {
    let mut rig = BaseRig::new();
    rig.warm_up();
    let n = per_cycles("base, step with a command decoded, four wheels", || {
        rig.cycle()
    });
    assert!(rig.driving(), "the rig never reached steady state");
    assert_eq!(n, 0, "allocations in {CYCLES} steps");
}

#[test]
fn codec_round_trip_allocations() {
    let mut seen = Vec::new();
    for (kind, mut round_trip) in codec_round_trips() {
        let n = allocations(|| {
            for _ in 0..CYCLES {
                round_trip();
            }
        });
        println!(
            "{kind}: {:.2} allocations per encode + decode",
            n as f64 / CYCLES as f64
        );
        seen.push((kind, n));
    }
    for ((kind, n), (want_kind, ceiling)) in seen.into_iter().zip(CODEC_CEILING) {
        assert_eq!(kind, want_kind);
        assert!(n <= ceiling * CYCLES, "{kind}: {n} > {}", ceiling * CYCLES);
    }
}

// The cores allocate nothing in steady state (names inline, joint and wheel values in
// fixed-capacity arrays, the output buffers reused); encoding allocates exactly the
// payload's own buffer, which Zenoh takes.
/// Per encode + decode, in the order of `codec_round_trips`: the encoded payload only.
const CODEC_CEILING: [(&str, u64); 4] = [
    ("joint_state", 1),
    ("cmd_vel", 1),
    ("wrench", 1),
    ("base_state", 1),
];

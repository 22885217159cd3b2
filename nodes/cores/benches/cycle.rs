//! Per-cycle cost of each node core in steady state, fed what the deployed nodes feed it
//! (`handguide_cores::rigs`): the arm's 1 kHz tick, a whole guide step (two joint states
//! decoded, the estimator, guidance and the command), the base's step; and the CBOR
//! encode + decode of each hot message against JSON (`serde_json`) in the same run. Each
//! bench first prints the allocations per cycle (`allocation-counter`, the same counts
//! `tests/allocations.rs` bounds).
//!
//! `cargo bench -p handguide-cores --bench cycle`

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::measurement::WallTime;
use criterion::{BatchSize, BenchmarkGroup, Criterion, criterion_group, criterion_main};
use handguide_cores::rigs::{self, ArmRig, BaseRig, GuideRig};
use handguide_protocol::codec;
use handguide_protocol::msg::Message;

fn per_cycle(name: &str, cycles: u64, mut f: impl FnMut()) {
    let n = allocation_counter::measure(|| {
        for _ in 0..cycles {
            f();
        }
    });
    println!(
        "{name}: {:.2} allocations, {:.0} bytes per cycle",
        n.count_total as f64 / cycles as f64,
        n.bytes_total as f64 / cycles as f64
    );
}

/// Times `cycles` calls of `cycle` on a fresh warm rig from `make` per sample (a rig runs
/// on payloads prepared for that many cycles).
fn warm_batches<R>(
    g: &mut BenchmarkGroup<'_, WallTime>,
    name: &str,
    cycles: usize,
    make: impl Fn() -> R,
    cycle: impl Fn(&mut R),
) {
    g.bench_function(name, |b| {
        b.iter_batched_ref(
            &make,
            |r| {
                for _ in 0..cycles {
                    cycle(r);
                }
            },
            BatchSize::PerIteration,
        )
    });
}

fn cores(c: &mut Criterion) {
    let mut arm = ArmRig::new();
    arm.warm_up();
    per_cycle("arm_tick", 1000, || {
        arm.cycle();
    });
    c.bench_function("arm_tick_1khz", |b| b.iter(|| black_box(arm.cycle())));

    // The guide and base rigs run on prepared payloads: a fresh warm rig per batch, timed
    // over all its prepared cycles (divide by rigs::GUIDE_CYCLES / BASE_CYCLES).
    let mut guide = GuideRig::new();
    guide.warm_up();
    per_cycle("guide_step", 1000, || guide.cycle());
    let mut g = c.benchmark_group("guide");
    g.sample_size(20);
    warm_batches(
        &mut g,
        "2000_steps_with_two_joint_states_each",
        rigs::GUIDE_CYCLES,
        || {
            let mut g = GuideRig::new();
            g.warm_up();
            g
        },
        GuideRig::cycle,
    );
    // The step alone (estimation, guidance, command, wrenches), the decoding left out.
    let mut rig = GuideRig::new();
    rig.warm_up();
    g.sample_size(100);
    g.bench_function("step_only", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                rig.feed();
                let t0 = Instant::now();
                rig.step();
                total += t0.elapsed();
            }
            total
        })
    });
    g.finish();

    let mut base = BaseRig::new();
    base.warm_up();
    per_cycle("base_step", 1000, || base.cycle());
    let mut g = c.benchmark_group("base");
    g.sample_size(20);
    warm_batches(
        &mut g,
        "2000_steps_with_command_and_wheels_each",
        rigs::BASE_CYCLES,
        || {
            let mut r = BaseRig::new();
            r.warm_up();
            r
        },
        BaseRig::cycle,
    );
    g.finish();
}

fn formats<M: Message + PartialEq>(c: &mut Criterion, kind: &str, m: &M) {
    let cbor = codec::encode(m).expect("a valid message");
    let json = serde_json::to_vec(m).expect("serialisable");
    println!(
        "{kind}: CBOR {} bytes, JSON {} bytes",
        cbor.len(),
        json.len()
    );
    per_cycle(&format!("{kind}_cbor_round_trip"), 1000, || {
        let b = codec::encode(m).expect("encode");
        black_box(codec::decode::<M>(&b).expect("decode"));
    });
    let mut g = c.benchmark_group(kind);
    g.bench_function("cbor_round_trip", |b| {
        b.iter(|| {
            let bytes = codec::encode(black_box(m)).expect("encode");
            codec::decode::<M>(&bytes).expect("decode")
        })
    });
    g.bench_function("json_round_trip", |b| {
        b.iter(|| {
            let bytes = serde_json::to_vec(black_box(m)).expect("encode");
            serde_json::from_slice::<M>(&bytes).expect("decode")
        })
    });
    g.bench_function("cbor_decode", |b| {
        b.iter(|| codec::decode::<M>(black_box(&cbor)).expect("decode"))
    });
    g.bench_function("json_decode", |b| {
        b.iter(|| serde_json::from_slice::<M>(black_box(&json)).expect("decode"))
    });
    g.finish();
}

fn codecs(c: &mut Criterion) {
    let (js, cmd, wrench, state) = rigs::hot_messages();
    formats(c, "joint_state", &js);
    formats(c, "cmd_vel", &cmd);
    formats(c, "wrench", &wrench);
    formats(c, "base_state", &state);
}

criterion_group!(cycle, cores, codecs);
criterion_main!(cycle);

//! Structure-aware fuzzing of every message decoder: valid messages of each kind, encoded,
//! then mutated inside their CBOR structure (a value of another type, a field removed or
//! added, a number made NaN, infinite, huge or negative, a string made long or odd, a list
//! emptied or lengthened, a tag wrapped around a value) or in their bytes (a byte changed,
//! inserted or deleted, the payload cut short), and decoded as *every* message kind.
//!
//! Checked for each case: no panic; a refusal is one of the codec's named kinds with a
//! description (its diagnostics counter, docs/PROTOCOL.md §2); a message that is accepted
//! passes its own validation (the decoder never hands out an invalid value).
//!
//! Cases per decoder: `HG_FUZZ_CASES` (default 2,000, the CI size; the soak runs it at
//! 1,000,000: docs/RELIABILITY.md). Deterministic for a case count (proptest's fixed seed).

use std::collections::BTreeMap;

use cbor4ii::core::Value;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

use super::*;
use crate::msg::arbitrary;
use crate::msg::*;

/// Cases per decoder.
fn cases() -> u32 {
    std::env::var("HG_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2_000)
}

/// The mutations' random source: proptest's generator, seeded per case.
struct Mix(TestRng);

impl Mix {
    fn new(seed: u64) -> Mix {
        let mut bytes = [0u8; 32];
        bytes[..8].copy_from_slice(&seed.to_le_bytes());
        Mix(TestRng::from_seed(RngAlgorithm::ChaCha, &bytes))
    }

    fn next(&mut self) -> u64 {
        self.0.next_u64()
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// A value of any CBOR kind, odd ones favoured.
fn odd_value(r: &mut Mix) -> Value {
    match r.below(14) {
        0 => Value::Null,
        1 => Value::Bool(r.next() & 1 == 0),
        2 => Value::Integer(-1),
        3 => Value::Integer(i128::from(u64::MAX)),
        4 => Value::Integer(-(i128::from(u64::MAX)) - 1),
        5 => Value::Float(f64::NAN),
        6 => Value::Float(f64::INFINITY),
        7 => Value::Float(-1e300),
        8 => Value::Text(String::new()),
        9 => Value::Text("x".repeat(r.below(2000))),
        10 => Value::Text("\u{0}/../*?".into()),
        11 => Value::Bytes(vec![0xff; r.below(64)]),
        12 => Value::Array(vec![Value::Null; r.below(300)]),
        _ => Value::Map(Vec::new()),
    }
}

/// Every node of the tree, depth first, as a path of child indices.
fn paths(v: &Value, at: &mut Vec<usize>, out: &mut Vec<Vec<usize>>) {
    out.push(at.clone());
    let children: Vec<&Value> = match v {
        Value::Array(a) => a.iter().collect(),
        Value::Map(m) => m.iter().map(|(_, v)| v).collect(),
        Value::Tag(_, v) => vec![v.as_ref()],
        _ => Vec::new(),
    };
    for (i, c) in children.into_iter().enumerate() {
        at.push(i);
        paths(c, at, out);
        at.pop();
    }
}

fn node_mut<'a>(v: &'a mut Value, path: &[usize]) -> &'a mut Value {
    let Some((i, rest)) = path.split_first() else {
        return v;
    };
    let child = match v {
        Value::Array(a) => &mut a[*i],
        Value::Map(m) => &mut m[*i].1,
        Value::Tag(_, v) => v.as_mut(),
        _ => unreachable!("paths() only descends into containers"),
    };
    node_mut(child, rest)
}

/// One structural mutation at a random node.
fn mutate_tree(root: &mut Value, r: &mut Mix) {
    let mut all = Vec::new();
    paths(root, &mut Vec::new(), &mut all);
    let path = all[r.below(all.len())].clone();
    let node = node_mut(root, &path);
    match (r.below(8), &mut *node) {
        (0, Value::Map(m)) if !m.is_empty() => {
            let i = r.below(m.len());
            m.remove(i);
        }
        (1, Value::Map(m)) => m.push((Value::Text(format!("k{}", r.below(9))), odd_value(r))),
        (2, Value::Map(m)) if !m.is_empty() => {
            // A duplicate key, with another value.
            let i = r.below(m.len());
            let k = m[i].0.clone();
            m.push((k, odd_value(r)));
        }
        (3, Value::Array(a)) => {
            if r.next() & 1 == 0 {
                a.clear();
            } else {
                let extra = a.first().cloned().unwrap_or(Value::Null);
                a.extend(std::iter::repeat_n(extra, 1 + r.below(300)));
            }
        }
        (4, Value::Float(f)) => {
            *f = [
                f64::NAN,
                f64::INFINITY,
                -f64::INFINITY,
                1e308,
                -0.0,
                f64::MIN_POSITIVE,
            ][r.below(6)]
        }
        (5, Value::Integer(i)) => {
            *i = [
                -1,
                0,
                i128::from(u64::MAX),
                i128::from(u32::MAX) + 1,
                -(1 << 70),
            ][r.below(5)]
        }
        (6, _) => {
            let inner = std::mem::replace(node, Value::Null);
            *node = Value::Tag(r.next() % 300, Box::new(inner));
        }
        _ => *node = odd_value(r),
    }
}

/// One byte-level mutation.
fn mutate_bytes(bytes: &mut Vec<u8>, r: &mut Mix) {
    if bytes.is_empty() {
        bytes.push(r.next() as u8);
        return;
    }
    let i = r.below(bytes.len());
    match r.below(4) {
        0 => bytes[i] = r.next() as u8,
        1 => bytes.insert(i, r.next() as u8),
        2 => {
            bytes.remove(i);
        }
        _ => bytes.truncate(i),
    }
}

/// Refusals by kind (the diagnostics counter each one increments).
type Tally = BTreeMap<&'static str, u64>;

/// Decodes `bytes` as `M`: no panic, a named refusal with a description, or a valid message.
fn check_as<M: Message>(bytes: &[u8], tally: &mut Tally) {
    match decode::<M>(bytes) {
        Ok(m) => {
            assert!(m.validate().is_ok(), "accepted an invalid {}", M::KIND);
            *tally.entry("accepted").or_default() += 1;
        }
        Err(e) => {
            assert!(!e.to_string().is_empty(), "unnamed refusal {e:?}");
            if let DecodeError::Invalid(v) = &e {
                assert!(
                    !v.field().is_empty(),
                    "an invalid value with no field: {e:?}"
                );
            }
            *tally.entry(e.counter_name()).or_default() += 1;
        }
    }
}

/// Decodes `bytes` as every message kind.
fn check_all(bytes: &[u8], tally: &mut Tally) {
    check_as::<JointState>(bytes, tally);
    check_as::<ArmWrench>(bytes, tally);
    check_as::<CmdVel>(bytes, tally);
    check_as::<BaseState>(bytes, tally);
    check_as::<EStop>(bytes, tally);
    check_as::<Diagnostics>(bytes, tally);
    check_as::<ParamSet>(bytes, tally);
    check_as::<ParamReply>(bytes, tally);
    check_as::<SimClock>(bytes, tally);
    check_as::<SimTruth>(bytes, tally);
    check_as::<SimGamepad>(bytes, tally);
    check_as::<CanFrames>(bytes, tally);
    let _ = decode_header(bytes);
    let _ = peek_schema(bytes);
}

/// Runs `cases()` mutated instances of messages drawn from `strategy`.
fn fuzz<M: Message + std::fmt::Debug>(strategy: impl Strategy<Value = M>) -> Tally {
    let config = Config {
        cases: cases(),
        failure_persistence: None,
        // Some strategies filter (a parameter reply's value must fit its name): at a million
        // cases their rejections exceed proptest's default limits, which are for tests, not
        // fuzzing.
        max_local_rejects: u32::MAX,
        max_global_rejects: u32::MAX,
        ..Config::default()
    };
    let rng = TestRng::deterministic_rng(RngAlgorithm::ChaCha);
    let mut runner = TestRunner::new_with_rng(config, rng);
    let mut tally = Tally::new();
    let t = std::cell::RefCell::new(&mut tally);
    runner
        .run(&(strategy, any::<u64>(), 1usize..4), |(msg, seed, n)| {
            let mut r = Mix::new(seed);
            let bytes = encode(&msg).unwrap();
            let mut tally = t.borrow_mut();
            if r.next() & 1 == 0 {
                let mut tree: Value = cbor4ii::serde::from_slice(&bytes).unwrap();
                for _ in 0..n {
                    mutate_tree(&mut tree, &mut r);
                }
                let mut w = cbor4ii::core::utils::BufWriter::new(Vec::new());
                cbor4ii::core::enc::Encode::encode(&tree, &mut w).unwrap();
                let mutated = w.into_inner();
                check_all(&mutated, &mut tally);
            } else {
                let mut mutated = bytes;
                for _ in 0..n {
                    mutate_bytes(&mut mutated, &mut r);
                }
                check_all(&mutated, &mut tally);
            }
            Ok(())
        })
        .unwrap();
    tally
}

macro_rules! fuzz_tests {
    ($($name:ident: $strategy:expr;)*) => {
        $(
            #[test]
            fn $name() {
                let tally = fuzz($strategy);
                println!("{}: {} cases, decoded as every kind: {tally:?}", stringify!($name), cases());
                // Mutations of valid messages are mostly refused; every kind of refusal
                // shows up somewhere, and nothing else does.
                for k in tally.keys() {
                    assert!(
                        ["accepted", "rx.oversize", "rx.unknown_schema", "rx.malformed", "rx.invalid"]
                            .contains(k),
                        "{k}"
                    );
                }
            }
        )*
    };
}

fuzz_tests! {
    fuzz_joint_state: arbitrary::joint_state();
    fuzz_arm_wrench: arbitrary::arm_wrench();
    fuzz_cmd_vel: arbitrary::cmd_vel();
    fuzz_base_state: arbitrary::base_state();
    fuzz_estop: arbitrary::estop();
    fuzz_diagnostics: arbitrary::diagnostics();
    fuzz_param_set: arbitrary::param_set();
    fuzz_param_reply: arbitrary::param_reply();
    fuzz_sim_clock: arbitrary::sim_clock();
    fuzz_sim_truth: arbitrary::sim_truth();
    fuzz_sim_gamepad: arbitrary::sim_gamepad();
    fuzz_can_frames: arbitrary::can_frames();
}

/// The mutations reach every refusal the codec names (a fuzzer that never produced an
/// invalid value or a wrong schema would test nothing).
#[test]
fn the_mutations_reach_every_kind_of_refusal() {
    let mut all = Tally::new();
    for t in [fuzz(arbitrary::cmd_vel()), fuzz(arbitrary::base_state())] {
        for (k, v) in t {
            *all.entry(k).or_default() += v;
        }
    }
    for k in [
        "accepted",
        "rx.unknown_schema",
        "rx.malformed",
        "rx.invalid",
    ] {
        assert!(
            all.get(k).is_some_and(|n| *n > 0),
            "{k} never produced: {all:?}"
        );
    }
}

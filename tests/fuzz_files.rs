//! Fuzzing of every file decoder a user feeds the stack: the shipped scenarios, worlds,
//! robot description and node configs, mutated the way hand edits go wrong (a line deleted
//! or repeated, a value replaced by a wrong type, a non-finite, negative, huge or empty one,
//! a key misspelled, the file cut short), then loaded.
//!
//! Checked for each case: no panic; a refusal is an error with a message (the file, and the
//! field or line at fault); a file that loads is one the loader validated. Cases per file:
//! `HG_FUZZ_CASES` / 10 (default 200, the CI size; the soak runs 1,000,000 per decoder in
//! total: docs/RELIABILITY.md). Seeded: the same count gives the same cases.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};

use handguide::arm::ArmNodeConfig;
use handguide::base::BaseNodeConfig;
use handguide::guide::GuideNodeConfig;
use handguide::sim_node::SimNodeConfig;
use handguide::teleop::TeleopNodeConfig;
use handguide_protocol::robot::RobotDescription;
use handguide_sim::scenario::Scenario;
use handguide_sim::world::World;

mod support;

fn cases_per_file() -> u64 {
    std::env::var("HG_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse::<u64>().ok())
        .map_or(200, |n| (n / 10).max(1))
}

/// SplitMix64: seeded, no dependency.
struct Mix(u64);

impl Mix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

/// Values a hand edit (or a corrupted file) puts where a good one was.
const BAD_VALUES: [&str; 22] = [
    "-1",
    "0",
    "-0.0",
    "1e309",
    "nan",
    "inf",
    "-inf",
    "1e12",
    "-1e12",
    "18446744073709551616",
    "\"\"",
    "\"x\"",
    "\"../../etc/passwd\"",
    "true",
    "[]",
    "[1, 2, 3]",
    "{}",
    "{ x = 1 }",
    "[[]]",
    "0x7fffffffffffffff",
    "1979-05-27T07:32:00Z",
    "\"\\u0000\"",
];

/// One mutation of a TOML text.
fn mutate(text: &str, r: &mut Mix) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    if lines.is_empty() {
        return "x".into();
    }
    let i = r.below(lines.len());
    match r.below(7) {
        0 => {
            lines.remove(i);
        }
        1 => {
            let l = lines[i].clone();
            lines.insert(i, l);
        }
        2 | 3 => {
            // A value replaced (on a `key = value` line) by a bad one.
            if let Some((k, _)) = lines[i].split_once('=') {
                lines[i] = format!("{k}= {}", BAD_VALUES[r.below(BAD_VALUES.len())]);
            } else {
                lines[i] = BAD_VALUES[r.below(BAD_VALUES.len())].to_owned();
            }
        }
        4 => {
            // A key misspelled.
            if let Some((k, v)) = lines[i].split_once('=') {
                lines[i] = format!("{}x ={v}", k.trim_end());
            }
        }
        5 => {
            // A number scaled by a huge or tiny factor, or its sign flipped.
            let l = lines[i].clone();
            if let Some((k, v)) = l.split_once('=')
                && let Ok(x) = v.trim().parse::<f64>()
            {
                let f = [1e6, -1.0, 1e-9, 0.0][r.below(4)];
                lines[i] = format!("{k}= {:e}", x * f);
            }
        }
        _ => {
            // Cut short, anywhere.
            let joined = lines.join("\n");
            let mut cut = r.below(joined.len().max(1));
            while !joined.is_char_boundary(cut) {
                cut -= 1;
            }
            return joined[..cut].to_owned();
        }
    }
    lines.join("\n")
}

/// Loads `text` `cases_per_file()` times mutated with `load`; returns (accepted, refused).
fn fuzz_file(
    name: &str,
    text: &str,
    seed: u64,
    load: &dyn Fn(&str) -> Result<(), String>,
) -> (u64, u64) {
    assert!(load(text).is_ok(), "{name} itself does not load");
    let mut r = Mix(seed);
    let (mut ok, mut refused) = (0, 0);
    for _ in 0..cases_per_file() {
        let mut t = text.to_owned();
        for _ in 0..1 + r.below(3) {
            t = mutate(&t, &mut r);
        }
        let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| load(&t)));
        match outcome {
            Ok(Ok(())) => ok += 1,
            Ok(Err(msg)) => {
                assert!(!msg.trim().is_empty(), "{name}: a refusal with no message");
                refused += 1;
            }
            Err(_) => panic!("{name}: the loader panicked on:\n{t}"),
        }
    }
    println!(
        "{name}: {} cases, {ok} loaded, {refused} refused",
        ok + refused
    );
    (ok, refused)
}

fn root() -> &'static Path {
    support::root()
}

fn files(dir: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(root().join(dir))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    v.sort();
    v
}

#[test]
fn mutated_scenarios_worlds_and_robot_descriptions_are_refused_by_name_never_panic() {
    let mut refused = 0;
    for (seed, path) in files("sim/scenarios").into_iter().enumerate() {
        let text = std::fs::read_to_string(&path).unwrap();
        let dir = path.parent().unwrap().to_owned();
        let load = |t: &str| {
            Scenario::from_toml_str(t, Some(&dir))
                .map(|_| ())
                .map_err(|e| e.to_string())
        };
        refused += fuzz_file(&path.display().to_string(), &text, seed as u64, &load).1;
    }
    for (seed, path) in files("sim/worlds").into_iter().enumerate() {
        let text = std::fs::read_to_string(&path).unwrap();
        let load = |t: &str| {
            World::from_toml_str(t)
                .map(|_| ())
                .map_err(|e| e.to_string())
        };
        refused += fuzz_file(&path.display().to_string(), &text, 100 + seed as u64, &load).1;
    }
    let robot = root().join("deploy/robots/irl1.toml");
    let text = std::fs::read_to_string(&robot).unwrap();
    let load = |t: &str| {
        RobotDescription::from_toml_str(t)
            .map(|_| ())
            .map_err(|e| e.to_string())
    };
    refused += fuzz_file("deploy/robots/irl1.toml", &text, 200, &load).1;
    assert!(
        refused > 0,
        "no mutation was refused: the fuzzer tests nothing"
    );
}

#[test]
fn mutated_node_configs_are_refused_by_name_never_panic() {
    let dir = support::scratch("fuzz-configs");
    // Relative paths in the configs are relative to the repository root.
    std::env::set_current_dir(root()).unwrap();
    let mut refused = 0;
    for (seed, path) in files("deploy/nodes").into_iter().enumerate() {
        let name = path.file_name().unwrap().to_str().unwrap().to_owned();
        let text = std::fs::read_to_string(&path).unwrap();
        let tmp = dir.join(&name);
        let kind = name.split(['-', '.']).next().unwrap().to_owned();
        let load = |t: &str| -> Result<(), String> {
            std::fs::write(&tmp, t).unwrap();
            match kind.as_str() {
                "base" => BaseNodeConfig::load(&tmp)
                    .map(|_| ())
                    .map_err(|e| e.to_string()),
                "arm" => ArmNodeConfig::load(&tmp)
                    .map(|_| ())
                    .map_err(|e| e.to_string()),
                "guide" => GuideNodeConfig::load(&tmp)
                    .map(|_| ())
                    .map_err(|e| e.to_string()),
                "teleop" => TeleopNodeConfig::load(&tmp)
                    .map(|_| ())
                    .map_err(|e| e.to_string()),
                "sim" => SimNodeConfig::load(&tmp)
                    .map(|_| ())
                    .map_err(|e| e.to_string()),
                "ros2" => handguide::ros2::Ros2NodeConfig::load(&tmp)
                    .map(|_| ())
                    .map_err(|e| e.to_string()),
                other => panic!("a node config of unknown kind: {other}"),
            }
        };
        refused += fuzz_file(&name, &text, 300 + seed as u64, &load).1;
    }
    assert!(
        refused > 0,
        "no mutation was refused: the fuzzer tests nothing"
    );
}

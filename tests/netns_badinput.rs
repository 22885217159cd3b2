//! Hostile input across the network, sent by an authorised identity (the torso's secured
//! config and CN=torso certificate, over TLS): from the torso host, `handguide tool pub-cmd-vel`
//! publishes oversize payloads, random bytes, a wrong schema version, stale (replayed old)
//! and future stamps, duplicates and sequence jumps at the base node on the base host. Each
//! is dropped (or, for gaps, accepted and counted) and counted in `<ns>/diag/base`, read by
//! the watcher on the base host; the base never moves.
//! Needs root and iproute2; skipped otherwise (a failure if `CI` is set).

#![allow(clippy::unwrap_used)]

mod netns;

use std::time::Duration;

use netns::*;

const N: u64 = 20;

#[test]
fn hostile_input_from_the_torso_is_counted_and_never_moves_the_base() {
    let Some(net) = Net::up("bad") else { return };
    let (_base, watch) = net.base_and_watcher();
    let before = latest_diag(&watch).unwrap();
    let t0 = now_ns();
    let n = N.to_string();
    // (name, flags, counter, expected increment); the moving ones command 0.3 m/s.
    let runs: [(&str, &[&str], &str, u64); 7] = [
        ("garbage", &["--garbage"], "rx.malformed", N),
        ("oversize", &["--oversize"], "rx.oversize", N),
        (
            "schema",
            &["--bad-schema", "--x-mps", "0.3"],
            "rx.unknown_schema",
            N,
        ),
        (
            "stale",
            &["--stale-ms", "1000", "--x-mps", "0.3"],
            "rx.stale",
            N,
        ),
        (
            "future",
            &["--future-ms", "1000", "--x-mps", "0.3"],
            "rx.future",
            N,
        ),
        // Exact copies of zero commands: the copy is refused.
        (
            "replay",
            &["--replay", "--node", "replayer"],
            "rx.duplicate",
            N,
        ),
        // Gaps are accepted by design (the newest command wins) but counted: missed numbers.
        (
            "jump",
            &["--seq-jump", "1000", "--node", "jumper"],
            "rx.gap",
            (N - 1) * 999,
        ),
    ];
    // One publisher at a time: under load, valid (replay, jump) commands delayed past the
    // 100 ms freshness window would rightly count as stale instead.
    for (name, flags, _, _) in &runs {
        let mut args = vec![
            "tool",
            "pub-cmd-vel",
            "--zenoh-config",
            SECURE_TORSO,
            "--rate-hz",
            "100",
            "--count",
            &n,
        ];
        args.extend_from_slice(flags);
        let mut p = net.spawn("torso", name, &args);
        assert!(
            p.wait_exit(Duration::from_secs(10)),
            "{name} did not finish"
        );
    }
    let expected: Vec<(&str, u64)> = runs.iter().map(|r| (r.2, r.3)).collect();
    let delta = |d: &serde_json::Map<String, serde_json::Value>, c: &str| {
        counter(d, c) - counter(&before, c)
    };
    let complete =
        || latest_diag(&watch).is_some_and(|d| expected.iter().all(|(c, v)| delta(&d, c) >= *v));
    let deadline = std::time::Instant::now() + Duration::from_secs(5);
    while !complete() && std::time::Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(20));
    }
    // One more diagnostics period so that late extras would show.
    std::thread::sleep(Duration::from_millis(250));
    let d = latest_diag(&watch).unwrap();
    for (c, v) in &expected {
        println!("{c}: sent {v}, counted {}", delta(&d, c));
    }
    println!(
        "rx.accepted: {} (replay originals + jumps, all zero commands)",
        delta(&d, "rx.accepted")
    );
    for (c, v) in &expected {
        assert_eq!(delta(&d, c), *v, "{c}");
    }
    assert_eq!(delta(&d, "rx.accepted"), 2 * N);
    assert_stopped_between(&watch, t0, now_ns(), "hostile input");
    let all = states(&watch);
    println!(
        "{} base states heard, max wheel speed command {:.3} m/s",
        all.len(),
        all.iter().map(|s| s.speed).fold(0.0, f64::max)
    );
}

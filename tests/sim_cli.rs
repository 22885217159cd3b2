//! `handguide sim` as a newcomer runs it, on the real process: stdout holds the result
//! alone (logs go to stderr), and Ctrl-C (SIGINT) stops every mode — lockstep, realtime,
//! recording — with a partial summary marked interrupted, the recording flushed, and a
//! non-zero exit status.

#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod support;

/// Starts `handguide sim <args>`, waits until the simulator runs, lets it run `run_for`,
/// sends SIGINT; returns (exit code, stdout, stderr).
fn interrupt_after(args: &[&str], run_for: Duration) -> (Option<i32>, String, String) {
    let dir = support::scratch(&format!("sigint-{}", args.len()));
    let err_path = dir.join("stderr.log");
    let err = std::fs::File::create(&err_path).unwrap();
    let mut child = Command::new(support::bin())
        .arg("sim")
        .args(args)
        .current_dir(support::root())
        .env("RUST_LOG", "info")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(err)
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(60);
    while !std::fs::read_to_string(&err_path)
        .unwrap_or_default()
        .contains("sim node running")
    {
        assert!(
            Instant::now() < deadline,
            "the simulator did not start:\n{}",
            std::fs::read_to_string(&err_path).unwrap_or_default()
        );
        assert!(child.try_wait().unwrap().is_none(), "exited early");
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(run_for);
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let deadline = Instant::now() + Duration::from_secs(30);
    let code = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s.code();
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("still running 30 s after SIGINT");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut out = String::new();
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut out)
        .unwrap();
    (code, out, std::fs::read_to_string(&err_path).unwrap())
}

/// Every stdout line is summary text: no log line (they go to stderr).
fn assert_result_only(out: &str) {
    const FIELDS: [&str; 12] = [
        "scenario ",
        "visits:",
        "reorientation stops:",
        "collisions:",
        "min clearance:",
        "peak force:",
        "path length:",
        "final pose:",
        "estimator invalid:",
        "wall time:",
        "recording:",
        "",
    ];
    for line in out.lines() {
        assert!(
            FIELDS.iter().any(|f| line.starts_with(f)) && !line.contains("INFO"),
            "not a summary line on stdout: {line:?}\n{out}"
        );
    }
}

#[test]
fn ctrl_c_stops_the_lockstep_run_with_a_partial_summary() {
    let dir = support::scratch("sigint-summary");
    let json = dir.join("summary.json");
    let (code, out, err) = interrupt_after(
        &["--scenario", "doorway", "--summary", json.to_str().unwrap()],
        Duration::from_secs(2),
    );
    assert_eq!(code, Some(130), "{out}\n{err}");
    assert!(out.contains("INTERRUPTED (partial summary)"), "{out}");
    assert_result_only(&out);
    assert!(err.contains("SIGINT"), "{err}");
    let s = support::read_summary(&json);
    assert_eq!(s["end_reason"], "interrupted");
    assert_eq!(s["completed"], false);
    // Part of the 31 s walk, not all of it, and not nothing.
    let t = s["duration_s"].as_f64().unwrap();
    assert!(t > 0.0 && t < 25.0, "{t}");
}

#[test]
fn ctrl_c_stops_a_realtime_run() {
    let (code, out, err) = interrupt_after(
        &["--scenario", "pull-both-forward", "--realtime"],
        Duration::from_secs(1),
    );
    assert_eq!(code, Some(130), "{out}\n{err}");
    assert!(out.contains("INTERRUPTED (partial summary)"), "{out}");
    assert_result_only(&out);
}

#[cfg(feature = "viz")]
#[test]
fn ctrl_c_flushes_the_recording() {
    let dir = support::scratch("sigint-rrd");
    let rrd = dir.join("run.rrd");
    let (code, out, err) = interrupt_after(
        &["--scenario", "doorway", "--save", rrd.to_str().unwrap()],
        Duration::from_secs(3),
    );
    assert_eq!(code, Some(130), "{out}\n{err}");
    assert!(out.contains("INTERRUPTED (partial summary)"), "{out}");
    assert_result_only(&out);
    // The file decodes to the end and holds the walk up to the interruption.
    let entities = support::rrd::read_rrd(&rrd);
    let robot = support::rrd::get(&entities, handguide::viz::paths::ROBOT);
    assert!(
        robot.translations_by_sim_time().len() > 10,
        "{} poses",
        robot.translations_by_sim_time().len()
    );
}

#[test]
fn a_plain_run_prints_the_result_alone_on_stdout() {
    // `-s`, as for `handguide-sim`.
    let out = Command::new(support::bin())
        .args(["sim", "-s", "turn-in-place-stick"])
        .current_dir(support::root())
        .env("RUST_LOG", "info")
        .output()
        .unwrap();
    let stdout = String::from_utf8(out.stdout).unwrap();
    let stderr = String::from_utf8(out.stderr).unwrap();
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(stdout.contains("completed in 4.00 s"), "{stdout}");
    assert_result_only(&stdout);
    assert!(stderr.contains("sim node running"), "{stderr}");
}

#[test]
fn the_built_in_scenarios_are_listed_by_the_names_that_load_them() {
    let out = Command::new(support::bin())
        .args(["sim", "--list"])
        .current_dir(support::root())
        .output()
        .unwrap();
    assert!(out.status.success());
    let listed: Vec<String> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(str::to_owned)
        .collect();
    let builtin: Vec<String> = handguide_sim::scenario::Scenario::builtin_names()
        .into_iter()
        .map(str::to_owned)
        .collect();
    assert_eq!(listed, builtin);
    assert!(listed.iter().any(|n| n == "doorway"), "{listed:?}");
    // Each name is one `--scenario` loads.
    for name in &listed {
        assert!(
            handguide_sim::scenario::Scenario::builtin_or_file(name).is_ok(),
            "{name}"
        );
    }
}

/// The latest diagnostics of each node of `nodes`, decoded, by node name.
type LatestDiag =
    std::sync::Arc<std::sync::Mutex<std::collections::BTreeMap<String, serde_json::Value>>>;

fn diag_counter(d: &serde_json::Value, name: &str) -> u64 {
    d["counters"]
        .as_array()
        .and_then(|cs| cs.iter().find(|c| c["name"] == name))
        .and_then(|c| c["value"].as_u64())
        .unwrap_or(0)
}

/// `handguide sim --realtime` on the doorway for a minute of wall time: the nodes follow
/// the simulator's clock, and no node refuses a message as future-stamped or stale (they
/// used to: the base's clock fell periods behind the guide's, so it refused about 40 % of
/// the guide's commands as from the future; docs/NODES.md, "Realtime").
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_realtime_minute_refuses_no_message_as_future_or_stale() {
    use handguide_protocol::codec;
    use handguide_protocol::msg::Diagnostics;

    let dir = support::scratch("realtime-minute");
    // The doorway walk, held for 60 s of simulated (here: wall) time whatever it reaches.
    let text = std::fs::read_to_string(support::root().join("sim/scenarios/doorway.toml"))
        .unwrap()
        .replace("duration_s = 180.0", "duration_s = 60.0")
        .replace(
            "[end]\noperator_finished = true\nin_region = \"return_goal\"\nafter_visiting = [\"goal\"]\n",
            "",
        );
    assert!(
        !text.contains("[end]"),
        "the doorway scenario's end changed: update this test"
    );
    let scenario = dir.join("doorway-minute.toml");
    std::fs::write(&scenario, text).unwrap();
    let summary = dir.join("summary.json");
    let port = handguide::zenoh_config::free_loopback_port().unwrap();
    let err = std::fs::File::create(dir.join("stderr.log")).unwrap();
    let mut child = Command::new(support::bin())
        .args(["sim", "--realtime", "--scenario"])
        .arg(&scenario)
        .arg("--summary")
        .arg(&summary)
        .args(["--listen", &format!("tcp/127.0.0.1:{port}")])
        .current_dir(support::root())
        .env("RUST_LOG", "info")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(err)
        .spawn()
        .unwrap();
    let session = loop {
        let cfg = handguide::zenoh_config::loopback_config(None, &[port]).unwrap();
        if let Ok(s) = zenoh::open(cfg).await {
            break s;
        }
        assert!(child.try_wait().unwrap().is_none(), "exited early");
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    let latest: LatestDiag = Default::default();
    let l = latest.clone();
    let sub = session.declare_subscriber("irl1/diag/*").await.unwrap();
    tokio::spawn(async move {
        while let Ok(s) = sub.recv_async().await {
            if let Ok(d) = codec::decode::<Diagnostics>(&s.payload().to_bytes()) {
                let name = d.header.source.as_str().to_owned();
                l.lock()
                    .unwrap()
                    .insert(name, serde_json::to_value(&d).unwrap());
            }
        }
    });
    let deadline = Instant::now() + Duration::from_secs(150);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < deadline, "the realtime minute did not end");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let log = std::fs::read_to_string(dir.join("stderr.log")).unwrap();
    assert!(status.success(), "{status:?}\n{log}");
    let s = support::read_summary(&summary);
    let t = s["duration_s"].as_f64().unwrap();
    assert!((t - 60.0).abs() < 0.5, "ran {t} s");
    assert!(
        s["path_length_m"].as_f64().unwrap() > 3.0,
        "the robot hardly moved: {s}"
    );
    let latest = latest.lock().unwrap().clone();
    for node in ["base", "guide", "arm"] {
        let d = latest
            .get(node)
            .unwrap_or_else(|| panic!("no diagnostics from {node}"));
        let (future, stale) = (diag_counter(d, "rx.future"), diag_counter(d, "rx.stale"));
        let stale_topics: u64 = d["counters"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|c| {
                let n = c["name"].as_str().unwrap_or("");
                n.ends_with("rx.future") || n.ends_with("rx.stale")
            })
            .map(|c| c["value"].as_u64().unwrap_or(0))
            .sum();
        println!(
            "{node}: rx.accepted {}, rx.future {future}, rx.stale {stale}, per-topic {stale_topics}",
            diag_counter(d, "rx.accepted")
        );
        assert_eq!(stale_topics, 0, "{node} refused messages by freshness: {d}");
    }
    // The base obeyed the guide at its 100 Hz rate all along (~59 s of diagnostics).
    let accepted = diag_counter(&latest["base"], "rx.accepted");
    assert!(accepted > 5_000, "base accepted only {accepted} commands");
}

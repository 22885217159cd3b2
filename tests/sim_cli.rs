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
    let out = Command::new(support::bin())
        .args(["sim", "--scenario", "turn-in-place-stick"])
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

//! The 1 kHz arm loop and the arm → guide → base chain held at wall-clock pace, 10 minutes
//! by default (docs/PERFORMANCE.md, "Sustained 1 kHz"), in two layouts:
//!
//! - `nodes` (as deployed): `handguide node sim --realtime` (the simulated hardware paced to
//!   wall time, CAN over the Zenoh tunnel) and the arm, guide and base nodes as separate
//!   processes **on their wall clocks** (the deployed configs with `clock = "wall"`), every
//!   pair linked on loopback;
//! - `embedded`: `handguide sim --realtime` (one process; the nodes step on the simulator's
//!   clock, each step released by its `SimClock` message).
//!
//! The doorway walk is held for the whole run. From every node's diagnostics over Zenoh:
//! missed periods (`loop.missed_periods`), the longest run of them (`loop.max_missed_run`),
//! the period jitter (`loop.jitter_p99_s` per 1 s window), the rate, the base's accepted
//! guide commands; and each process's resident memory from `/proc`. Prints a table, whose
//! first row is the baseline of the same run: the nodes' wall ticker at 1 kHz with no work
//! behind it, in this process (what it misses, the machine missed).
//!
//! `cargo bench -p handguide --no-default-features --bench sustained` (`HG_SUSTAIN_S=60` for
//! a minute, `HG_SUSTAIN_LAYOUT=nodes` or `embedded` for one layout, `HG_SUSTAIN_FIFO=arm`
//! to run the named processes under `chrt -f 50`, real-time scheduled; needs root or
//! `CAP_SYS_NICE`).

#[path = "support.rs"]
mod support;

use std::collections::BTreeMap;
use std::process::{Child, Command};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use handguide::clock::deadline::DeadlineTicker;
use handguide::gauges::LoopMeter;
use handguide::zenoh_config::{free_loopback_port, loopback_config};
use handguide_protocol::codec;
use handguide_protocol::msg::Diagnostics;
use support::{Error, edited_config as config};

/// What one node's diagnostics said over the run.
#[derive(Debug, Default, Clone)]
struct NodeSeen {
    windows: u64,
    missed_periods: u64,
    max_missed_run: f64,
    jitter_p99_s: Vec<f64>,
    rate_hz: Vec<f64>,
    accepted: u64,
    first_accepted: Option<(Instant, u64)>,
}

/// The baseline of the same run: the nodes' wall ticker (a [`DeadlineTicker`] and a
/// [`LoopMeter`], as in every node's shell) at 1 kHz with no work behind it, on a thread and
/// runtime of its own in this process, until `stop`. What it misses, the machine missed.
fn bare_ticker(stop: Arc<AtomicBool>) -> std::thread::JoinHandle<Result<NodeSeen, String>> {
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .map_err(|e| e.to_string())?;
        rt.block_on(async move {
            let period = Duration::from_millis(1);
            let mut tick = DeadlineTicker::start("hg-bare", period).map_err(|e| e.to_string())?;
            let mut meter = LoopMeter::new(period, Duration::from_secs(1), Instant::now());
            let mut seen = NodeSeen::default();
            while !stop.load(Ordering::Relaxed) {
                tick.tick().await;
                let now = Instant::now();
                seen.missed_periods += meter.tick(now);
                if meter.diag_due(now) {
                    seen.windows += 1;
                    seen.rate_hz.push(meter.rate_hz());
                    for (name, v) in meter.loop_gauges() {
                        match name {
                            "loop.jitter_p99_s" => seen.jitter_p99_s.push(v),
                            "loop.max_missed_run" => {
                                seen.max_missed_run = seen.max_missed_run.max(v)
                            }
                            _ => {}
                        }
                    }
                }
            }
            Ok(seen)
        })
    })
}

fn counter(d: &Diagnostics, name: &str) -> u64 {
    d.counters
        .iter()
        .filter(|c| c.name == name)
        .map(|c| c.value)
        .sum()
}

fn gauge(d: &Diagnostics, name: &str) -> Option<f64> {
    d.gauges.iter().find(|g| g.name == name).map(|g| g.value)
}

fn rss_kib(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn main() -> Result<(), Error> {
    let seconds: u64 = std::env::var("HG_SUSTAIN_S")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(600);
    let layouts = match std::env::var("HG_SUSTAIN_LAYOUT").ok().as_deref() {
        Some("nodes") => vec!["nodes"],
        Some("embedded") => vec!["embedded"],
        _ => vec!["nodes", "embedded"],
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    for layout in layouts {
        rt.block_on(run(layout, seconds))?;
    }
    Ok(())
}

async fn run(layout: &str, seconds: u64) -> Result<(), Error> {
    let dir = std::env::temp_dir().join(format!(
        "handguide-sustained-{}-{layout}",
        std::process::id()
    ));
    std::fs::create_dir_all(&dir)?;
    let scenario = config(
        &dir,
        "sim/scenarios/doorway.toml",
        "doorway-held.toml",
        &[
            ("duration_s = 180.0", &format!("duration_s = {seconds}.0")),
            (
                "[end]\noperator_finished = true\nin_region = \"return_goal\"\nafter_visiting = [\"goal\"]\n",
                "",
            ),
        ],
    )?;
    let bin = env!("CARGO_BIN_EXE_handguide");
    // `HG_SUSTAIN_FIFO=arm` (or `arm,base`, …): those processes run under `chrt -f 50`,
    // every thread SCHED_FIFO, as the commented lines of deploy/systemd/handguide-arm.service
    // would deploy them.
    let fifo = std::env::var("HG_SUSTAIN_FIFO").unwrap_or_default();
    let spawn = |args: Vec<String>, log: &str| -> Result<Killed, Error> {
        let name = log.trim_end_matches(".log");
        let mut cmd = if fifo.split(',').any(|n| n.trim() == name) {
            let mut c = Command::new("chrt");
            c.args(["-f", "50", bin]);
            c
        } else {
            Command::new(bin)
        };
        let child = support::spawn_node(&mut cmd, &args, &dir.join(log))?;
        Ok(Killed(child))
    };
    let ep = |p: u16| format!("tcp/127.0.0.1:{p}");
    let mut ports = Vec::new();
    let mut procs: Vec<(&str, Killed)> = Vec::new();
    if layout == "embedded" {
        let port = free_loopback_port()?;
        ports.push(port);
        let args = vec![
            "sim".into(),
            "--realtime".into(),
            "--scenario".into(),
            scenario.display().to_string(),
            "--listen".into(),
            ep(port),
        ];
        procs.push(("sim", spawn(args, "sim.log")?));
    } else {
        let sim = config(
            &dir,
            "deploy/nodes/sim.toml",
            "sim.toml",
            &[
                (
                    "participants = [\"arm\", \"teleop\", \"guide\", \"base\"]",
                    "participants = []",
                ),
                ("pacing = \"lockstep\"", "pacing = \"realtime\""),
            ],
        )?;
        let wall = [("clock = \"sim\"", "clock = \"wall\"")];
        let nodes = [
            (
                "arm",
                config(&dir, "deploy/nodes/arm-sim.toml", "arm.toml", &wall)?,
            ),
            (
                "guide",
                config(&dir, "deploy/nodes/guide-sim.toml", "guide.toml", &wall)?,
            ),
            (
                "base",
                config(&dir, "deploy/nodes/base-sim.toml", "base.toml", &wall)?,
            ),
        ];
        for _ in 0..4 {
            ports.push(free_loopback_port()?);
        }
        // The nodes first (they wait for the simulated bus), each linked to the ones before.
        for (i, (name, cfg)) in nodes.iter().enumerate() {
            let mut args = vec![
                "node".into(),
                (*name).into(),
                "--config".into(),
                cfg.display().to_string(),
                "--listen".into(),
                ep(ports[i + 1]),
            ];
            for p in &ports[1..i + 1] {
                args.extend(["--connect".into(), ep(*p)]);
            }
            procs.push((name, spawn(args, &format!("{name}.log"))?));
        }
        let args = support::node_sim_realtime_args(
            &sim,
            &scenario,
            ep(ports[0]),
            ports[1..].iter().map(|p| ep(*p)),
        );
        procs.push(("sim", spawn(args, "sim.log")?));
    }
    let session = loop {
        if let Ok(s) = zenoh::open(loopback_config(None, &ports)?).await {
            break s;
        }
        for (name, p) in &mut procs {
            if p.0.try_wait()?.is_some() {
                return Err(format!("{name} exited early; see {}", dir.display()).into());
            }
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    let seen: Arc<Mutex<BTreeMap<String, NodeSeen>>> = Arc::default();
    let s = seen.clone();
    let sub = session.declare_subscriber("irl1/diag/*").await?;
    tokio::spawn(async move {
        while let Ok(sample) = sub.recv_async().await {
            let Ok(d) = codec::decode::<Diagnostics>(&sample.payload().to_bytes()) else {
                continue;
            };
            let mut all = s.lock().unwrap_or_else(|e| e.into_inner());
            let n = all.entry(d.header.source.as_str().to_owned()).or_default();
            n.windows += 1;
            n.missed_periods = counter(&d, "loop.missed_periods");
            if let Some(v) = gauge(&d, "loop.max_missed_run") {
                n.max_missed_run = n.max_missed_run.max(v);
            }
            n.jitter_p99_s.extend(gauge(&d, "loop.jitter_p99_s"));
            n.rate_hz.extend(gauge(&d, "loop.rate_hz"));
            n.accepted = counter(&d, "rx.accepted");
            if n.first_accepted.is_none() && n.accepted > 0 {
                n.first_accepted = Some((Instant::now(), n.accepted));
            }
        }
    });
    let stop_bare = Arc::new(AtomicBool::new(false));
    let bare = bare_ticker(stop_bare.clone());
    let start = Instant::now();
    let mut rss: BTreeMap<&str, Vec<(Duration, u64)>> = BTreeMap::new();
    let sim_index = procs.iter().position(|(n, _)| *n == "sim").unwrap_or(0);
    let status = loop {
        if let Some(st) = procs[sim_index].1.0.try_wait()? {
            break st;
        }
        if start.elapsed() > Duration::from_secs(seconds + 120) {
            return Err("the simulation did not end".into());
        }
        for (name, p) in &procs {
            if let Some(kib) = rss_kib(p.0.id()) {
                rss.entry(name).or_default().push((start.elapsed(), kib));
            }
        }
        tokio::time::sleep(Duration::from_secs(1)).await;
    };
    let end = Instant::now();
    if !status.success() {
        return Err(format!("the simulation failed ({status}); see {}", dir.display()).into());
    }
    stop_bare.store(true, Ordering::Relaxed);
    let bare = bare.join().map_err(|_| "the bare ticker panicked")??;
    let mut seen = seen.lock().unwrap_or_else(|e| e.into_inner()).clone();
    seen.insert("bare ticker".into(), bare);
    println!("\n{layout}: {seconds} s at wall-clock pace (the doorway held)");
    println!(
        "| node | nominal | windows | steps missed | share | longest run | jitter p99, median window | jitter p99, worst window | rate, median window | rate, lowest inner window |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (node, nominal_hz) in [
        ("bare ticker", 1000.0),
        ("arm", 1000.0),
        ("guide", 100.0),
        ("base", 100.0),
    ] {
        let Some(n) = seen.get(node) else {
            println!("| {node} | no diagnostics |");
            continue;
        };
        let sorted = |v: &[f64]| {
            let mut v = v.to_vec();
            v.sort_by(f64::total_cmp);
            v
        };
        let j = sorted(&n.jitter_p99_s);
        let median = j.get(j.len() / 2).copied().unwrap_or(f64::NAN);
        let worst = j.last().copied().unwrap_or(f64::NAN);
        // The first and last windows are partial (start-up, shut-down).
        let inner = match n.rate_hz.len() {
            0..=2 => &n.rate_hz[..],
            len => &n.rate_hz[1..len - 1],
        };
        let r = sorted(inner);
        let steps = nominal_hz * seconds as f64;
        println!(
            "| {node} | {nominal_hz} Hz | {} | {} | {:.4} % | {} | {:.0} µs | {:.0} µs | {:.1} Hz | {:.1} Hz |",
            n.windows,
            n.missed_periods,
            100.0 * n.missed_periods as f64 / steps,
            n.max_missed_run,
            median * 1e6,
            worst * 1e6,
            r.get(r.len() / 2).copied().unwrap_or(f64::NAN),
            r.first().copied().unwrap_or(f64::NAN),
        );
    }
    if let Some(b) = seen.get("base")
        && let Some((t, first)) = b.first_accepted
    {
        let per_s = (b.accepted - first) as f64 / end.duration_since(t).as_secs_f64();
        println!("base: {} commands accepted, {per_s:.1} per s", b.accepted);
    }
    let warm_s = 30.min(seconds / 2);
    for (name, samples) in &rss {
        let warm = samples
            .iter()
            .find(|(t, _)| t.as_secs() >= warm_s)
            .map_or(0, |(_, k)| *k);
        let last = samples.last().map_or(0, |(_, k)| *k);
        println!(
            "{name}: resident {warm} KiB at {warm_s} s, {last} KiB at the end ({:+} KiB)",
            last as i64 - warm as i64
        );
    }
    session.close().await?;
    Ok(())
}

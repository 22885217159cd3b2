//! The pipeline through the real nodes as separate processes (docs/PERFORMANCE.md, "The
//! pipeline through the nodes"): the zenoh_hop bench's `pipeline` rows.
//!
//! `handguide node sim --realtime` (the simulated hardware paced to wall time: the clock at
//! 1 kHz, the joint and wheel modules on their CAN buses) and `node arm`, `node guide`,
//! `node base` as four processes, every pair linked directly, the nodes **on the
//! simulator's clock** (the deployed `-sim` configs). Each step of a node is released by the
//! clock and by its predecessors' acknowledgements (arm → guide → base), so at every 10 ms
//! tick the bus frames due by that tick reach the wheel commands of that tick through the
//! three processes in sequence, with no stage waiting for a period of its own: the pipeline's
//! own latency, the sampling delays of free-running wall clocks taken out (stated beside the
//! figures in the docs).
//!
//! This process watches with a session of its own, linked to all four: it timestamps at
//! arrival (in Zenoh's callback) the simulator's `sim/clock` of each tick (published after
//! the tick's bus frames) and the nodes' CAN batches (`sim/can/<bus>/to_devices`, stamped
//! with the step's simulated time). For a tick `t`:
//!
//! - `arm`, 1 kHz loop, 200 Hz exchange: the arm's command batch stamped `t` minus the clock
//!   of `t`: one hop (simulator → arm) and the arm's step;
//! - `chain`, 100 Hz: the base's wheel command batch stamped `t` minus the clock of `t`:
//!   three hops in sequence (simulator → arm → guide → base) and three steps.
//!
//! Both arrivals are one hop to this process, from different senders; their difference is
//! the time from the simulator's put to the node's put, with the two hops' jitter in it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use handguide::zenoh_config::free_loopback_port;
use handguide_protocol::codec;
use handguide_protocol::msg::{CanFrames, SimClock, SimTickDone};

use crate::support::{Error, edited_config};
use crate::{Link, NS_PREFIX, pki_dir};

/// The topology's hosts for the networked rows: the simulator in a host of its own, as in
/// deploy/netns/run-stack.sh.
pub const HOSTS: &str = "base:1 torso:2 sim:5";

const MS: u64 = 1_000_000;

/// One pipeline row: latencies in µs.
pub struct PipelineRow {
    pub link: Link,
    pub path: &'static str,
    pub hops: u32,
    pub rate_hz: u32,
    pub cycles: usize,
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
    /// Ticks of this path whose batch never came.
    pub lost: usize,
    /// The chain's stages (empty for the arm's path).
    pub stages: Vec<Stage>,
}

struct Killed(&'static str, Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.1.kill();
        let _ = self.1.wait();
    }
}

/// A Zenoh config file for a node: a peer without scouting (the endpoints come as flags),
/// with mutual TLS as `identity` for a TLS link.
fn zenoh_file(dir: &Path, link: Link, identity: &str) -> Result<PathBuf, Error> {
    use serde_json::json;
    let mut c = json!({ "mode": "peer", "scouting": { "multicast": { "enabled": false } } });
    if link == Link::NetnsTls {
        let pki = pki_dir();
        let f = |name: String| json!(pki.join(name));
        c["transport"] = json!({ "link": { "tls": {
            "root_ca_certificate": f("ca.pem".into()),
            "enable_mtls": true,
            "listen_certificate": f(format!("{identity}.pem")),
            "listen_private_key": f(format!("{identity}.key")),
            "connect_certificate": f(format!("{identity}.pem")),
            "connect_private_key": f(format!("{identity}.key")),
        } } });
    }
    let path = dir.join(format!("zenoh-{identity}.json5"));
    std::fs::write(&path, serde_json::to_string_pretty(&c)?)?;
    Ok(path)
}

/// Where a process of the pipeline runs: its host (namespace) and address.
fn host_of(link: Link, name: &str) -> (&'static str, &'static str) {
    match (link, name) {
        (Link::Loopback, _) => ("", "127.0.0.1"),
        (_, "base") => ("base", "base.local"),
        (_, "sim") => ("sim", "sim.local"),
        _ => ("torso", "torso.local"),
    }
}

fn endpoint(link: Link, name: &str, port: u16) -> String {
    let scheme = if link == Link::NetnsTls { "tls" } else { "tcp" };
    format!("{scheme}/{}:{port}", host_of(link, name).1)
}

/// What the watcher heard: per simulated tick, the first arrival of each kind.
#[derive(Default)]
struct Heard {
    clock: BTreeMap<u64, Instant>,
    arm: BTreeMap<u64, Instant>,
    base: BTreeMap<u64, Instant>,
    /// The arm's and the guide's acknowledgements, by the step they end (`tick_ns` + 1 ns −
    /// the node's period): the end of each stage of the chain.
    arm_done: BTreeMap<u64, Instant>,
    guide_done: BTreeMap<u64, Instant>,
}

/// One stage of the chain: from one arrival to the next, µs.
pub struct Stage {
    pub name: &'static str,
    pub p50: f64,
    pub p99: f64,
}

fn percentile(sorted: &[Duration], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i].as_secs_f64() * 1e6
}

/// Runs the pipeline once over `link` for `cycles` 100 Hz ticks (and the arm's exchanges in
/// the same time), and returns its two rows; with `raw_beside` (the bench's executable), a
/// raw ping/pong at 1 kHz runs meanwhile, from the first clock the watcher hears, for
/// `8 × cycles` round trips (eight tenths of the measured time), and its row too.
pub async fn run(
    link: Link,
    cycles: usize,
    raw_beside: Option<&Path>,
) -> Result<(Vec<PipelineRow>, Option<crate::Row>), Error> {
    let dir = std::env::temp_dir().join(format!(
        "handguide-pipeline-{}-{}",
        std::process::id(),
        link.name()
    ));
    std::fs::create_dir_all(&dir)?;
    // A tenth more at the start, not counted, and a second for the start-up.
    let warm = cycles / 10;
    let seconds = (cycles + warm) as f64 / 100.0 + 2.0;
    let duration = format!("duration_s = {seconds:.1}");
    let scenario = edited_config(
        &dir,
        "sim/scenarios/doorway.toml",
        "doorway-held.toml",
        &[
            ("duration_s = 180.0", &duration),
            (
                "[end]\noperator_finished = true\nin_region = \"return_goal\"\nafter_visiting = [\"goal\"]\n",
                "",
            ),
        ],
    )?;
    let loopback_zenoh = "zenoh = \"deploy/zenoh/loopback.json5\"";
    let zenoh_line = |identity: &str| -> Result<String, Error> {
        Ok(format!(
            "zenoh = \"{}\"",
            zenoh_file(&dir, link, identity)?.display()
        ))
    };
    let sim_cfg = edited_config(
        &dir,
        "deploy/nodes/sim.toml",
        "sim.toml",
        &[
            (
                "participants = [\"arm\", \"teleop\", \"guide\", \"base\"]",
                "participants = [\"arm\", \"guide\", \"base\"]",
            ),
            ("pacing = \"lockstep\"", "pacing = \"realtime\""),
            (loopback_zenoh, &zenoh_line("sim")?),
        ],
    )?;
    let nodes = [
        (
            "base",
            edited_config(
                &dir,
                "deploy/nodes/base-sim.toml",
                "base.toml",
                &[(loopback_zenoh, &zenoh_line("base")?)],
            )?,
        ),
        (
            "arm",
            edited_config(
                &dir,
                "deploy/nodes/arm-sim.toml",
                "arm.toml",
                &[(loopback_zenoh, &zenoh_line("torso")?)],
            )?,
        ),
        (
            "guide",
            edited_config(
                &dir,
                "deploy/nodes/guide-sim.toml",
                "guide.toml",
                &[(loopback_zenoh, &zenoh_line("torso")?)],
            )?,
        ),
    ];
    // `HG_HOP_BIN`: another build of the nodes (a baseline to compare in one session).
    let bin =
        std::env::var("HG_HOP_BIN").unwrap_or_else(|_| env!("CARGO_BIN_EXE_handguide").into());
    let bin = bin.as_str();
    let spawn = |name: &'static str, args: Vec<String>| -> Result<Killed, Error> {
        let host = host_of(link, name).0;
        let mut cmd = if host.is_empty() || host == "torso" {
            // This process already runs in the torso host for a networked link.
            Command::new(bin)
        } else {
            let mut c = Command::new("ip");
            c.args(["netns", "exec", &format!("{NS_PREFIX}{host}"), bin]);
            c
        };
        let child = crate::support::spawn_node(&mut cmd, &args, &dir.join(format!("{name}.log")))?;
        Ok(Killed(name, child))
    };
    // The nodes first (they wait for the simulated bus and clock), each dialling the ones
    // before it, then the simulator dialling them all: every pair linked directly.
    let mut procs = Vec::new();
    let mut eps: Vec<String> = Vec::new();
    for (name, cfg) in &nodes {
        let port = free_loopback_port()?;
        let mut args: Vec<String> = vec![
            "node".into(),
            (*name).into(),
            "--config".into(),
            cfg.display().to_string(),
            "--listen".into(),
            endpoint(link, name, port),
        ];
        for ep in &eps {
            args.extend(["--connect".into(), ep.clone()]);
        }
        eps.push(endpoint(link, name, port));
        procs.push(spawn(name, args)?);
    }
    let sim_port = free_loopback_port()?;
    let args = crate::support::node_sim_realtime_args(
        &sim_cfg,
        &scenario,
        endpoint(link, "sim", sim_port),
        eps.iter().cloned(),
    );
    eps.push(endpoint(link, "sim", sim_port));

    // The watcher first, so that it hears the first ticks.
    let watcher = {
        let tls = (link == Link::NetnsTls).then(|| (pki_dir(), "torso"));
        let tls = tls.as_ref().map(|(p, id)| (p.as_path(), *id));
        crate::config(&[], &eps, tls)?
    };
    procs.push(spawn("sim", args)?);
    let session = loop {
        if let Ok(s) = zenoh::open(watcher.clone()).await {
            break s;
        }
        for p in &mut procs {
            if p.1.try_wait()?.is_some() {
                return Err(format!("{} exited early; see {}", p.0, dir.display()).into());
            }
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let heard: Arc<Mutex<Heard>> = Arc::default();
    let mut subs = Vec::new();
    for (key, kind) in [
        ("irl1/sim/clock", 0u8),
        ("irl1/sim/can/torso/to_devices", 1),
        ("irl1/sim/can/base/to_devices", 2),
        ("irl1/sim/tick_done/arm", 3),
        ("irl1/sim/tick_done/guide", 4),
    ] {
        let h = heard.clone();
        subs.push(
            session
                .declare_subscriber(key)
                .callback(move |s| {
                    let at = Instant::now();
                    let bytes = s.payload().to_bytes();
                    let stamp = match kind {
                        0 => codec::decode::<SimClock>(&bytes).map(|c| c.sim_time_ns),
                        1 | 2 => codec::decode::<CanFrames>(&bytes).map(|b| b.header.stamp_ns),
                        // The step an acknowledgement ends: its next step − 1 ns, less the
                        // node's period (1 ms, 10 ms).
                        _ => codec::decode::<SimTickDone>(&bytes).map(|d| {
                            (d.tick_ns + 1).saturating_sub(if kind == 3 { MS } else { 10 * MS })
                        }),
                    };
                    let Ok(stamp) = stamp else { return };
                    let mut h = h.lock().unwrap_or_else(|e| e.into_inner());
                    let map = match kind {
                        0 => &mut h.clock,
                        1 => &mut h.arm,
                        2 => &mut h.base,
                        3 => &mut h.arm_done,
                        _ => &mut h.guide_done,
                    };
                    map.entry(stamp).or_insert(at);
                })
                .await?,
        );
    }
    let sim = procs.len() - 1;
    let deadline = Instant::now() + Duration::from_secs_f64(seconds * 2.0 + 60.0);
    let mut beside = None;
    let status = loop {
        if let Some(st) = procs[sim].1.try_wait()? {
            break st;
        }
        if Instant::now() > deadline {
            return Err(format!("the simulation did not end; see {}", dir.display()).into());
        }
        let running = !heard
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clock
            .is_empty();
        if let Some(exe) = raw_beside.filter(|_| running && beside.is_none()) {
            // The run has started: the raw ping/pong beside it, while the nodes go on.
            let port = free_loopback_port()?;
            let _pong = crate::spawn_pong(exe, link, "raw", port)?;
            let mut row = crate::run(link, "raw", 1000, port, 8 * cycles).await?;
            row.variant = crate::LOADED_VARIANT;
            beside = Some(row);
            continue;
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    if !status.success() {
        return Err(format!("the simulation failed ({status}); see {}", dir.display()).into());
    }
    drop(subs);
    session.close().await?;
    drop(procs);
    let heard = std::mem::take(&mut *heard.lock().unwrap_or_else(|e| e.into_inner()));
    // The ticks the watcher heard the clock of, from the first one a batch of the path
    // answered (before that the nodes were still joining), the first tenth dropped: each
    // arm batch (the arm's exchanges, counted from its own steps: a step it skips when the
    // clock runs away shifts them), and every 10 ms tick for the chain (the base steps at
    // the multiples of its period).
    let ticks = |out: &BTreeMap<u64, Instant>, every_ns: Option<u64>, want: usize| {
        let first = out.keys().next().copied().unwrap_or(u64::MAX);
        let ticks: Vec<u64> = match every_ns {
            Some(every) => heard
                .clock
                .range(first..)
                .map(|(t, _)| *t)
                .filter(|t| t % every == 0)
                .collect(),
            None => out
                .keys()
                .copied()
                .filter(|t| heard.clock.contains_key(t))
                .collect(),
        };
        ticks
            .into_iter()
            .skip(want / 10)
            .take(want)
            .collect::<Vec<_>>()
    };
    let between = |ticks: &[u64], from: &BTreeMap<u64, Instant>, to: &BTreeMap<u64, Instant>| {
        let mut lat = Vec::with_capacity(ticks.len());
        let mut lost = 0;
        for t in ticks {
            match (from.get(t), to.get(t)) {
                (Some(a), Some(b)) => lat.push(b.saturating_duration_since(*a)),
                _ => lost += 1,
            }
        }
        lat.sort();
        (lat, lost)
    };
    let mut rows = Vec::new();
    for (path, hops, rate_hz, every_ns) in [
        ("arm", 1u32, 200u32, None),
        ("chain", 3, 100, Some(10 * MS)),
    ] {
        let out = if path == "arm" {
            &heard.arm
        } else {
            &heard.base
        };
        let ticks = ticks(out, every_ns, cycles * rate_hz as usize / 100);
        let (lat, lost) = between(&ticks, &heard.clock, out);
        let stages = if path == "chain" {
            [
                ("clock → arm's step done", &heard.clock, &heard.arm_done),
                (
                    "arm's → guide's step done",
                    &heard.arm_done,
                    &heard.guide_done,
                ),
                (
                    "guide's step done → wheel batch",
                    &heard.guide_done,
                    &heard.base,
                ),
            ]
            .into_iter()
            .map(|(name, a, b)| {
                let (l, _) = between(&ticks, a, b);
                Stage {
                    name,
                    p50: percentile(&l, 0.50),
                    p99: percentile(&l, 0.99),
                }
            })
            .collect()
        } else {
            Vec::new()
        };
        rows.push(PipelineRow {
            link,
            path,
            hops,
            rate_hz,
            cycles: lat.len(),
            p50: percentile(&lat, 0.50),
            p99: percentile(&lat, 0.99),
            p999: percentile(&lat, 0.999),
            max: percentile(&lat, 1.0),
            lost,
            stages,
        });
    }
    for r in &rows {
        println!(
            "{} pipeline {} ({} hops, {} Hz): {} cycles, p50 {:.0} µs, p99 {:.0}, p99.9 {:.0}, max {:.0}, lost {}",
            link.name(),
            r.path,
            r.hops,
            r.rate_hz,
            r.cycles,
            r.p50,
            r.p99,
            r.p999,
            r.max,
            r.lost
        );
        for st in &r.stages {
            println!("  {}: p50 {:.0} µs, p99 {:.0}", st.name, st.p50, st.p99);
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    Ok((rows, beside))
}

//! One Zenoh hop between two processes on loopback, raw and through a node's work, measured
//! in the same run (docs/PERFORMANCE.md, "One hop").
//!
//! A ping/pong in the manner of zenoh's `z_ping`/`z_pong`: this program starts a copy of
//! itself as the pong process (its own Zenoh peer session, listening on a loopback port),
//! connects to it, and at a fixed rate puts one payload on `hgbench/ping` and waits for the
//! answer on `hgbench/pong` before the next period. Three pongs, each in a fresh process:
//!
//! - `raw`: the payload (a 206-byte encoded joint state) put back as it came, the
//!   publishers declared as the nodes declare theirs (Zenoh's defaults);
//! - `raw-express`: the same with `express` publishers (no batching under back-pressure);
//! - `guide`: what the guide node does with a joint state: decoded and checked by the guide
//!   core's inbox, one guide step, the command sealed and put (`cmd_vel`, 111 bytes).
//!
//! Round trip = two hops; a figure "per hop" is half the round trip. Each row is 10,000
//! cycles at 1 kHz and at 100 Hz (`HG_HOP_CYCLES` for fewer; `HG_HOP_ONLY=raw,guide` and
//! `HG_HOP_RATES=100` for some rows only).
//!
//! `cargo bench -p handguide --no-default-features --bench zenoh_hop`

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use handguide::zenoh_config::{free_loopback_port, loopback_config};
use handguide_cores::guide::{GuideCore, GuideCoreConfig, GuideLoop};
use handguide_cores::inbox::Outbox;
use handguide_protocol::msg::{ArmSide, CmdSource, CmdVel, JointState, joint_values};
use handguide_protocol::robot::RobotDescription;
use handguide_protocol::{Header, NodeName, codec};

const PING: &str = "hgbench/ping";
const PONG: &str = "hgbench/pong";
const MS: u64 = 1_000_000;
const VARIANTS: [&str; 3] = ["raw", "raw-express", "guide"];

type Error = Box<dyn std::error::Error + Send + Sync>;

fn wall_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

fn main() -> Result<(), Error> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    match std::env::var("HG_HOP_PONG") {
        Ok(variant) => {
            let port: u16 = std::env::var("HG_HOP_PORT")?.parse()?;
            rt.block_on(pong(&variant, port))
        }
        Err(_) => rt.block_on(drive()),
    }
}

/// The pong process: answers every ping until its parent kills it.
async fn pong(variant: &str, port: u16) -> Result<(), Error> {
    let session = zenoh::open(loopback_config(Some(port), &[])?).await?;
    let express = variant == "raw-express";
    let sub = session.declare_subscriber(PING).await?;
    let publisher = session.declare_publisher(PONG).express(express).await?;
    let mut guide = (variant == "guide").then(|| {
        let core = GuideCore::new(&RobotDescription::irl1(), GuideCoreConfig::default())
            .unwrap_or_else(|e| panic!("the default guide core: {e}"));
        let name = NodeName::new("guide").unwrap_or_else(|e| panic!("{e}"));
        (GuideLoop::new(core, 20 * MS), Outbox::<CmdVel>::new(name))
    });
    while let Ok(sample) = sub.recv_async().await {
        match &mut guide {
            None => publisher.put(sample.payload().clone()).await?,
            Some((g, out)) => {
                let now = wall_ns();
                let payload = sample.payload().to_bytes();
                g.on_joint_state(ArmSide::Left, &payload, now);
                let cmd = g.step(now).cmd.unwrap_or(CmdVel {
                    header: Header::new(NodeName::new("guide")?, 0, now),
                    source: CmdSource::Guide,
                    x_mps: 0.0,
                    y_mps: 0.0,
                    yaw_radps: 0.0,
                });
                publisher.put(out.seal(cmd, now)?).await?;
            }
        }
    }
    Ok(())
}

struct PongProcess(Child);

impl Drop for PongProcess {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn joint_state(seq: u64) -> Result<Vec<u8>, Error> {
    let js = JointState {
        header: Header::new(NodeName::new("arm")?, seq, wall_ns()),
        side: ArmSide::Left,
        position_rad: joint_values(&[0.05, -0.4, 0.02, 0.85]).ok_or("4 joints")?,
        velocity_radps: joint_values(&[0.0; 4]).ok_or("4 joints")?,
        torque_nm: joint_values(&[0.1; 4]).ok_or("4 joints")?,
    };
    Ok(codec::encode(&js)?)
}

/// Percentiles of round trips, µs.
struct Row {
    variant: &'static str,
    rate_hz: u32,
    p50: f64,
    p99: f64,
    p999: f64,
    max: f64,
    lost: usize,
}

fn percentile(sorted: &[Duration], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i].as_secs_f64() * 1e6
}

async fn drive() -> Result<(), Error> {
    let cycles: usize = std::env::var("HG_HOP_CYCLES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10_000);
    let exe = std::env::current_exe()?;
    // `HG_HOP_ONLY=guide,raw` and `HG_HOP_RATES=100` pick rows (all by default).
    let only = std::env::var("HG_HOP_ONLY").unwrap_or_default();
    let rates: Vec<u32> = std::env::var("HG_HOP_RATES")
        .ok()
        .map(|v| v.split(',').filter_map(|r| r.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![1000, 100]);
    let mut rows = Vec::new();
    for variant in VARIANTS {
        if !only.is_empty() && !only.split(',').any(|v| v.trim() == variant) {
            continue;
        }
        for &rate_hz in &rates {
            let port = free_loopback_port()?;
            let child = Command::new(&exe)
                .env("HG_HOP_PONG", variant)
                .env("HG_HOP_PORT", port.to_string())
                .stdin(Stdio::null())
                .spawn()?;
            let _pong = PongProcess(child);
            rows.push(run(variant, rate_hz, port, cycles).await?);
        }
    }
    println!("\nround trip (two hops), µs, {cycles} cycles each; per hop = half");
    println!("| pong | rate | p50 | p99 | p99.9 | max | lost |");
    println!("|---|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {} Hz | {:.0} | {:.0} | {:.0} | {:.0} | {} |",
            r.variant, r.rate_hz, r.p50, r.p99, r.p999, r.max, r.lost
        );
    }
    for rate_hz in [1000u32, 100] {
        let at = |v: &str| rows.iter().find(|r| r.variant == v && r.rate_hz == rate_hz);
        if let (Some(raw), Some(guide)) = (at("raw"), at("guide")) {
            println!(
                "{rate_hz} Hz: guide / raw p50 {:.2}, p99 {:.2}",
                guide.p50 / raw.p50,
                guide.p99 / raw.p99
            );
        }
    }
    Ok(())
}

async fn run(variant: &'static str, rate_hz: u32, port: u16, cycles: usize) -> Result<Row, Error> {
    let session = zenoh::open(loopback_config(None, &[port])?).await?;
    let sub = session.declare_subscriber(PONG).await?;
    let publisher = session
        .declare_publisher(PING)
        .express(variant == "raw-express")
        .await?;
    // Until the pong answers (its process starting, the link and the declarations up).
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        publisher.put(joint_state(0)?).await?;
        if tokio::time::timeout(Duration::from_millis(50), sub.recv_async())
            .await
            .is_ok()
        {
            break;
        }
        if Instant::now() > deadline {
            return Err(format!("{variant}: the pong never answered").into());
        }
    }
    while tokio::time::timeout(Duration::from_millis(100), sub.recv_async())
        .await
        .is_ok()
    {}
    let period = Duration::from_secs_f64(1.0 / f64::from(rate_hz));
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut rtts = Vec::with_capacity(cycles);
    let mut lost = 0;
    // A tenth more at the start, not counted: the first cycles at a new rate.
    for k in 0..cycles + cycles / 10 {
        tick.tick().await;
        let payload = joint_state(k as u64 + 1)?;
        let t0 = Instant::now();
        publisher.put(payload).await?;
        match tokio::time::timeout(Duration::from_millis(100), sub.recv_async()).await {
            Ok(Ok(_)) if k >= cycles / 10 => rtts.push(t0.elapsed()),
            Ok(Ok(_)) => {}
            _ if k >= cycles / 10 => lost += 1,
            _ => {}
        }
    }
    session.close().await?;
    rtts.sort();
    let row = Row {
        variant,
        rate_hz,
        p50: percentile(&rtts, 0.50),
        p99: percentile(&rtts, 0.99),
        p999: percentile(&rtts, 0.999),
        max: percentile(&rtts, 1.0),
        lost,
    };
    println!(
        "{variant} at {rate_hz} Hz: p50 {:.0} µs, p99 {:.0}, p99.9 {:.0}, max {:.0}, lost {lost}",
        row.p50, row.p99, row.p999, row.max
    );
    Ok(row)
}

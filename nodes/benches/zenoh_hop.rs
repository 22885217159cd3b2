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
//! Then, per link, `pipeline` (module `hop_pipeline.rs`): a feedback frame on the simulated
//! bus to the wheel command frame through the arm, guide and base nodes as separate
//! processes, 10,000 cycles of the 100 Hz chain (and twice as many exchanges of the arm's
//! 1 kHz loop in the same run), with each figure's ratio to the raw hop of the same link and
//! run.
//!
//! Links (`HG_HOP_LINKS`, default `loopback`): `loopback` (both processes on 127.0.0.1),
//! `netns` (the pong in the `base` host of the network-namespace topology,
//! deploy/netns/topology.sh, the driver in its `torso` host: TCP across veth pairs and a
//! bridge, two network stacks) and `netns-tls` (the same over TLS with mutual
//! authentication, certificates made by deploy/pki/gen-certs.sh). With a netns link the
//! whole run, loopback rows included, is made in the `torso` namespace (root needed), so
//! every row is measured in the same run.
//!
//! With `HG_HOP_LOADED=1` a raw ping/pong at 1 kHz also runs beside each pipeline run, for
//! most of its measured ticks, in the same load (its two processes add to it): a second
//! baseline, of the same moment and machine state, and a second ratio column.
//!
//! `cargo bench -p handguide --no-default-features --bench zenoh_hop`
//! `HG_HOP_ONLY=raw,pipeline cargo bench -p handguide --no-default-features --bench zenoh_hop`
//! (`HG_HOP_BIN=path/to/handguide` runs the pipeline on another build of the nodes)
//! `HG_HOP_LINKS=loopback,netns,netns-tls cargo bench -p handguide --no-default-features --bench zenoh_hop`

#[path = "hop_pipeline.rs"]
mod pipeline;
#[path = "support.rs"]
mod support;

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
/// The row of the raw ping/pong run beside a pipeline run (`HG_HOP_LOADED=1`).
const LOADED_VARIANT: &str = "raw beside the pipeline";
/// The topology's namespace prefix for this bench (its own, beside any test's).
const NS_PREFIX: &str = "hghop-";
/// The `base` host's address in the topology (and in its certificate's SANs).
const BASE_IP: &str = "10.77.0.1";

/// How the ping and pong processes are linked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Link {
    Loopback,
    Netns,
    NetnsTls,
}

impl Link {
    fn name(self) -> &'static str {
        match self {
            Link::Loopback => "loopback",
            Link::Netns => "netns",
            Link::NetnsTls => "netns-tls",
        }
    }

    fn parse(s: &str) -> Result<Link, Error> {
        [Link::Loopback, Link::Netns, Link::NetnsTls]
            .into_iter()
            .find(|l| l.name() == s.trim())
            .ok_or_else(|| {
                format!("HG_HOP_LINKS: unknown link {s:?} (loopback, netns, netns-tls)").into()
            })
    }
}

fn set(c: &mut zenoh::Config, key: &str, value: serde_json::Value) -> Result<(), Error> {
    c.insert_json5(key, &value.to_string())
        .map_err(|e| format!("{key}: {e}"))?;
    Ok(())
}

/// A peer listening on `listen` and connecting to `connect`, no scouting; with `tls`, mutual
/// TLS as `identity` (the PKI's `<identity>.pem` / `.key`) trusting the PKI's CA.
fn config(
    listen: &[String],
    connect: &[String],
    tls: Option<(&std::path::Path, &str)>,
) -> Result<zenoh::Config, Error> {
    use serde_json::json;
    let mut c = zenoh::Config::default();
    set(&mut c, "mode", json!("peer"))?;
    set(&mut c, "listen/endpoints", json!(listen))?;
    set(&mut c, "connect/endpoints", json!(connect))?;
    set(&mut c, "scouting/multicast/enabled", json!(false))?;
    if let Some((pki, id)) = tls {
        let f = |name: String| json!(pki.join(name));
        set(
            &mut c,
            "transport/link/tls/root_ca_certificate",
            f("ca.pem".into()),
        )?;
        set(&mut c, "transport/link/tls/enable_mtls", json!(true))?;
        for side in ["listen", "connect"] {
            set(
                &mut c,
                &format!("transport/link/tls/{side}_certificate"),
                f(format!("{id}.pem")),
            )?;
            set(
                &mut c,
                &format!("transport/link/tls/{side}_private_key"),
                f(format!("{id}.key")),
            )?;
        }
    }
    Ok(c)
}

fn pki_dir() -> std::path::PathBuf {
    std::env::var_os("HG_HOP_PKI")
        .map(Into::into)
        .unwrap_or_else(|| std::env::temp_dir().join("hghop-pki"))
}

/// The pong's session: listening where the driver will dial.
fn pong_config(link: Link, port: u16) -> Result<zenoh::Config, Error> {
    let pki = pki_dir();
    match link {
        Link::Loopback => Ok(loopback_config(Some(port), &[])?),
        Link::Netns => config(&[format!("tcp/{BASE_IP}:{port}")], &[], None),
        Link::NetnsTls => config(
            &[format!("tls/{BASE_IP}:{port}")],
            &[],
            Some((&pki, "base")),
        ),
    }
}

/// The driver's session: dialling the pong.
fn driver_config(link: Link, port: u16) -> Result<zenoh::Config, Error> {
    let pki = pki_dir();
    match link {
        Link::Loopback => Ok(loopback_config(None, &[port])?),
        Link::Netns => config(&[], &[format!("tcp/{BASE_IP}:{port}")], None),
        Link::NetnsTls => config(
            &[],
            &[format!("tls/{BASE_IP}:{port}")],
            Some((&pki, "torso")),
        ),
    }
}

fn links() -> Result<Vec<Link>, Error> {
    std::env::var("HG_HOP_LINKS")
        .unwrap_or_else(|_| "loopback".into())
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(Link::parse)
        .collect()
}

/// The topology script with this bench's namespaces: the `base` and `torso` hosts.
fn topology(args: &[&str]) -> Result<(), Error> {
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/netns/topology.sh");
    let status = Command::new("bash")
        .arg(script)
        .args(args)
        .env("HG_NETNS_PREFIX", NS_PREFIX)
        .env("HG_NETNS_HOSTS", pipeline::HOSTS)
        .status()?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("topology.sh {args:?}: {status}").into())
    }
}

/// Sets up the namespaces and the PKI, runs this bench again inside the `torso` host, and
/// takes the namespaces down again whatever happened.
fn in_torso_namespace() -> Result<(), Error> {
    topology(&["up"])?;
    let result = (|| -> Result<(), Error> {
        let pki = pki_dir();
        let certs =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/pki/gen-certs.sh");
        let out = Command::new("bash").arg(certs).arg(&pki).output()?;
        if !out.status.success() {
            return Err(format!("gen-certs.sh: {}", String::from_utf8_lossy(&out.stderr)).into());
        }
        let status = Command::new("ip")
            .args(["netns", "exec", &format!("{NS_PREFIX}torso")])
            .arg(std::env::current_exe()?)
            .env("HG_HOP_IN_TORSO", "1")
            .env("HG_HOP_PKI", &pki)
            .status()?;
        if status.success() {
            Ok(())
        } else {
            Err(format!("the run in the torso namespace: {status}").into())
        }
    })();
    let down = topology(&["down"]);
    result.and(down)
}

use support::Error;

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
            let link = Link::parse(&std::env::var("HG_HOP_LINK")?)?;
            rt.block_on(pong(&variant, port, link))
        }
        Err(_) => {
            let links = links()?;
            if links.iter().any(|l| *l != Link::Loopback)
                && std::env::var_os("HG_HOP_IN_TORSO").is_none()
            {
                drop(rt);
                return in_torso_namespace();
            }
            rt.block_on(drive(&links))
        }
    }
}

/// The pong process: answers every ping until its parent kills it.
async fn pong(variant: &str, port: u16, link: Link) -> Result<(), Error> {
    let session = zenoh::open(pong_config(link, port)?).await?;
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

/// Starts the pong process of `variant` on `port`: in the `base` host for a netns link,
/// beside the driver otherwise.
fn spawn_pong(
    exe: &std::path::Path,
    link: Link,
    variant: &str,
    port: u16,
) -> Result<PongProcess, Error> {
    let mut cmd = match link {
        Link::Loopback => Command::new(exe),
        Link::Netns | Link::NetnsTls => {
            let mut c = Command::new("ip");
            c.args(["netns", "exec", &format!("{NS_PREFIX}base")])
                .arg(exe);
            c
        }
    };
    let child = cmd
        .env("HG_HOP_PONG", variant)
        .env("HG_HOP_PORT", port.to_string())
        .env("HG_HOP_LINK", link.name())
        .env("HG_HOP_PKI", pki_dir())
        .stdin(Stdio::null())
        .spawn()?;
    Ok(PongProcess(child))
}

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
    link: Link,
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

async fn drive(links: &[Link]) -> Result<(), Error> {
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
    for &link in links {
        for variant in VARIANTS {
            if !only.is_empty() && !only.split(',').any(|v| v.trim() == variant) {
                continue;
            }
            for &rate_hz in &rates {
                let port = free_loopback_port()?;
                let _pong = spawn_pong(&exe, link, variant, port)?;
                rows.push(run(link, variant, rate_hz, port, cycles).await?);
            }
        }
    }
    let mut pipes = Vec::new();
    // `HG_HOP_LOADED=1`: a raw ping/pong at 1 kHz runs beside each pipeline run, under the
    // same load (its two processes add to it), as a baseline of the same moment.
    let loaded = std::env::var("HG_HOP_LOADED").is_ok_and(|v| v == "1");
    if only.is_empty() || only.split(',').any(|v| v.trim() == "pipeline") {
        for &link in links {
            let (rows_of_link, beside) =
                pipeline::run(link, cycles, loaded.then_some(exe.as_path())).await?;
            pipes.extend(rows_of_link);
            rows.extend(beside);
        }
    }
    println!("\nround trip (two hops), µs, {cycles} cycles each; per hop = half");
    println!("| link | pong | rate | p50 | p99 | p99.9 | max | lost |");
    println!("|---|---|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {} | {} Hz | {:.0} | {:.0} | {:.0} | {:.0} | {} |",
            r.link.name(),
            r.variant,
            r.rate_hz,
            r.p50,
            r.p99,
            r.p999,
            r.max,
            r.lost
        );
    }
    if !pipes.is_empty() {
        println!(
            "\npipeline through the nodes, µs (bound: 1.5 × hops × the raw one-hop p99 of the link, at 1 kHz)"
        );
        println!(
            "| link | path | hops | rate | cycles | p50 | p99 | p99.9 | max | lost | p99 / (hops × raw hop p99) | the same against the raw hop beside it (HG_HOP_LOADED=1) |"
        );
        println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
        for p in &pipes {
            let ratio_to = |variant: &str| {
                rows.iter()
                    .find(|r| r.link == p.link && r.variant == variant && r.rate_hz == 1000)
                    .map_or(f64::NAN, |r| p.p99 / (f64::from(p.hops) * r.p99 / 2.0))
            };
            let (ratio, ratio_loaded) = (ratio_to("raw"), ratio_to(LOADED_VARIANT));
            println!(
                "| {} | {} | {} | {} Hz | {} | {:.0} | {:.0} | {:.0} | {:.0} | {} | {:.2} | {:.2} |",
                p.link.name(),
                p.path,
                p.hops,
                p.rate_hz,
                p.cycles,
                p.p50,
                p.p99,
                p.p999,
                p.max,
                p.lost,
                ratio,
                ratio_loaded
            );
        }
    }
    for &link in links {
        for rate_hz in [1000u32, 100] {
            let at = |l: Link, v: &str| {
                rows.iter()
                    .find(|r| r.link == l && r.variant == v && r.rate_hz == rate_hz)
            };
            if let (Some(raw), Some(guide)) = (at(link, "raw"), at(link, "guide")) {
                println!(
                    "{} {rate_hz} Hz: guide / raw p50 {:.2}, p99 {:.2}",
                    link.name(),
                    guide.p50 / raw.p50,
                    guide.p99 / raw.p99
                );
            }
            if link != Link::Loopback
                && let (Some(base), Some(raw)) = (at(Link::Loopback, "raw"), at(link, "raw"))
            {
                println!(
                    "{} {rate_hz} Hz: raw / loopback raw p50 {:.2}, p99 {:.2}",
                    link.name(),
                    raw.p50 / base.p50,
                    raw.p99 / base.p99
                );
            }
        }
    }
    Ok(())
}

async fn run(
    link: Link,
    variant: &'static str,
    rate_hz: u32,
    port: u16,
    cycles: usize,
) -> Result<Row, Error> {
    let session = zenoh::open(driver_config(link, port)?).await?;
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
        link,
        variant,
        rate_hz,
        p50: percentile(&rtts, 0.50),
        p99: percentile(&rtts, 0.99),
        p999: percentile(&rtts, 0.999),
        max: percentile(&rtts, 1.0),
        lost,
    };
    println!(
        "{} {variant} at {rate_hz} Hz: p50 {:.0} µs, p99 {:.0}, p99.9 {:.0}, max {:.0}, lost {lost}",
        link.name(),
        row.p50,
        row.p99,
        row.p999,
        row.max
    );
    Ok(row)
}

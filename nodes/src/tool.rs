//! `handguide tool ...`: small processes for bring-up and the networked tests
//! (tests/netns_*.rs): a velocity-command publisher that can also misbehave on purpose, and a
//! watcher printing what the base says, one JSON object a line.
//!
//! ```text
//! handguide tool pub-cmd-vel [--namespace irl1] [--source guide] [--rate-hz 50]
//!     [--x-mps 0.2] [--y-mps 0] [--yaw-radps 0] [--count N] [--duration-s S]
//!     [--garbage | --oversize | --bad-schema] [--stale-ms N] [--future-ms N]
//!     [--replay] [--seq-jump N] [--log-sends] [zenoh flags]
//! handguide tool watch [--namespace irl1] [--node base]... [--duration-s S] [zenoh flags]
//! handguide tool estop --action engage|reset [--reason R] [zenoh flags]
//! handguide tool junk --key cmd_vel/teleop --count N [--seed S] [--rate-hz R] [zenoh flags]
//! ```

use std::io::Write;
use std::time::Duration;

use handguide::clock::{Clock, WallClock};
use handguide::runtime::NodeError;
use handguide::zenoh_config::ZenohArgs;
use handguide_protocol::keys::KeySpace;
use handguide_protocol::msg::{BaseState, CmdSource, CmdVel, Diagnostics};
use handguide_protocol::{Header, NodeName, SCHEMA_VERSION, codec};
use serde_json::json;

/// The tools.
#[derive(clap::Subcommand, Debug)]
pub enum ToolCommand {
    /// Publish velocity commands at a fixed rate (optionally hostile ones: garbage,
    /// oversize, wrong schema, stale or future stamps, duplicates, sequence jumps).
    PubCmdVel(PubCmdVelArgs),
    /// Print `<ns>/base/state`, `<ns>/diag/<node>` and every `<ns>/cmd_vel/*` heard, one JSON
    /// object a line on stdout, each with the receive time `t_ns` (Unix ns).
    Watch(WatchArgs),
    /// Publish one e-stop request (engage or reset) once a subscriber of `<ns>/estop` is
    /// matched.
    Estop(EstopArgs),
    /// Publish a burst of junk (random bytes, oversize payloads, unknown schemas, cut-short
    /// messages) on one key, once a subscriber is matched; every payload is one its receiver
    /// must refuse and count.
    Junk(JunkArgs),
}

/// `handguide tool estop` options.
#[derive(clap::Args, Debug)]
pub struct EstopArgs {
    /// Key space namespace.
    #[arg(long, default_value = "irl1")]
    namespace: String,
    /// `engage` or `reset`.
    #[arg(long)]
    action: String,
    /// Why (for the receivers' logs).
    #[arg(long, default_value = "handguide tool estop")]
    reason: String,
    /// Header source node name.
    #[arg(long, default_value = "operator")]
    node: String,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// `handguide tool junk` options.
#[derive(clap::Args, Debug)]
pub struct JunkArgs {
    /// Key space namespace.
    #[arg(long, default_value = "irl1")]
    namespace: String,
    /// The key under the namespace, e.g. `cmd_vel/teleop`, `estop`,
    /// `torso/arm/left/joint_state`.
    #[arg(long)]
    key: String,
    /// How many payloads.
    #[arg(long, default_value_t = 100)]
    count: u64,
    /// Seed of the payloads (same seed, same bytes).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Publication rate.
    #[arg(long, default_value_t = 200.0)]
    rate_hz: f64,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// `handguide tool pub-cmd-vel` options.
#[derive(clap::Args, Debug)]
pub struct PubCmdVelArgs {
    /// Key space namespace.
    #[arg(long, default_value = "irl1")]
    namespace: String,
    /// Command source: teleop, guide, nav or scripted.
    #[arg(long, default_value = "guide")]
    source: String,
    /// Header source node name (default: the source's name).
    #[arg(long)]
    node: Option<String>,
    /// Publication rate.
    #[arg(long, default_value_t = 50.0)]
    rate_hz: f64,
    /// Forward speed, m/s.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    x_mps: f64,
    /// Leftward speed, m/s.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    y_mps: f64,
    /// Yaw rate, rad/s.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    yaw_radps: f64,
    /// Stop after this many publications.
    #[arg(long)]
    count: Option<u64>,
    /// Stop after this long.
    #[arg(long)]
    duration_s: Option<f64>,
    /// Publish random bytes instead of commands.
    #[arg(long)]
    garbage: bool,
    /// Publish payloads larger than the codec's limit.
    #[arg(long)]
    oversize: bool,
    /// Publish commands with a schema version this build does not speak.
    #[arg(long)]
    bad_schema: bool,
    /// Stamp each command this many ms in the past (replayed old traffic).
    #[arg(long, value_name = "MS")]
    stale_ms: Option<u64>,
    /// Stamp each command this many ms in the future.
    #[arg(long, value_name = "MS")]
    future_ms: Option<u64>,
    /// Send every command twice (the second copy is a replay of the first).
    #[arg(long)]
    replay: bool,
    /// Advance the sequence number by N per command instead of 1.
    #[arg(long, value_name = "N")]
    seq_jump: Option<u64>,
    /// Print one JSON line per publication (`kind: "sent"`).
    #[arg(long)]
    log_sends: bool,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// `handguide tool watch` options.
#[derive(clap::Args, Debug)]
pub struct WatchArgs {
    /// Key space namespace.
    #[arg(long, default_value = "irl1")]
    namespace: String,
    /// The node whose diagnostics to print (repeat for several).
    #[arg(long = "node", default_values_t = [String::from("base")])]
    nodes: Vec<String>,
    /// Stop after this long.
    #[arg(long)]
    duration_s: Option<f64>,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// Runs one tool.
pub async fn run(cmd: ToolCommand) -> Result<(), NodeError> {
    match cmd {
        ToolCommand::PubCmdVel(a) => pub_cmd_vel(a).await,
        ToolCommand::Watch(a) => watch(a).await,
        ToolCommand::Estop(a) => estop(a).await,
        ToolCommand::Junk(a) => junk(a).await,
    }
}

fn cfg_err(e: impl std::fmt::Display) -> NodeError {
    NodeError::Config(e.to_string())
}

fn parse_source(s: &str) -> Result<CmdSource, NodeError> {
    CmdSource::ALL
        .into_iter()
        .find(|c| c.as_str() == s)
        .ok_or_else(|| {
            cfg_err(format!(
                "--source {s}: expected teleop, guide, nav or scripted"
            ))
        })
}

fn line(v: &serde_json::Value) {
    let mut out = std::io::stdout().lock();
    // A closed stdout (the reader went away) is not an error worth dying for.
    let _ = writeln!(out, "{v}");
    let _ = out.flush();
}

/// A small xorshift generator: garbage needs to be unpredictable, not cryptographic.
fn xorshift(state: &mut u64) -> u64 {
    *state ^= *state << 13;
    *state ^= *state >> 7;
    *state ^= *state << 17;
    *state
}

/// The encoded command with its header's schema field rewritten to `schema`.
fn with_schema(bytes: &[u8], schema: u8) -> Vec<u8> {
    // CBOR: text(6) "schema" then the unsigned value (< 24 encodes in one byte).
    let key = b"\x66schema";
    let mut out = bytes.to_vec();
    if let Some(i) = out.windows(key.len()).position(|w| w == key)
        && let Some(v) = out.get_mut(i + key.len())
    {
        *v = schema.min(23);
    }
    out
}

async fn pub_cmd_vel(a: PubCmdVelArgs) -> Result<(), NodeError> {
    let source = parse_source(&a.source)?;
    let node = NodeName::new(a.node.as_deref().unwrap_or(source.as_str())).map_err(cfg_err)?;
    let keys = KeySpace::new(&a.namespace).map_err(cfg_err)?;
    if !(a.rate_hz > 0.0 && a.rate_hz <= 1000.0) {
        return Err(cfg_err("--rate-hz: expected (0, 1000]"));
    }
    let zconfig = a.zenoh.to_config(None).map_err(cfg_err)?;
    let session = zenoh::open(zconfig).await.map_err(NodeError::zenoh)?;
    // Block under congestion: every payload is meant to reach the receiver.
    let publisher = session
        .declare_publisher(keys.cmd_vel(source))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .map_err(NodeError::zenoh)?;
    let clock = WallClock::new();
    let start = clock.now_ns();
    let mut rng = start | 1;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / a.rate_hz));
    let deadline = a
        .duration_s
        .map(|s| tokio::time::Instant::now() + Duration::from_secs_f64(s.max(0.0)));
    let ms = 1_000_000u64;
    let mut seq = 0u64;
    let mut sent = 0u64;
    loop {
        if a.count.is_some_and(|n| sent >= n)
            || deadline.is_some_and(|d| tokio::time::Instant::now() >= d)
        {
            break;
        }
        tokio::select! {
            _ = tick.tick() => {}
            _ = tokio::signal::ctrl_c() => break,
        }
        let now = clock.now_ns();
        let stamp = match (a.stale_ms, a.future_ms) {
            (Some(s), _) => now.saturating_sub(s * ms),
            (None, Some(f)) => now.saturating_add(f * ms),
            (None, None) => now,
        };
        let cmd = CmdVel {
            header: Header::new(node.clone(), seq, stamp),
            source,
            x_mps: a.x_mps,
            y_mps: a.y_mps,
            yaw_radps: a.yaw_radps,
        };
        seq = seq.saturating_add(a.seq_jump.unwrap_or(1).max(1));
        let bytes = if a.garbage {
            let len = 1 + (xorshift(&mut rng) % 200) as usize;
            (0..len).map(|_| xorshift(&mut rng) as u8).collect()
        } else if a.oversize {
            vec![0xa1; codec::MAX_PAYLOAD_BYTES + 1 + (xorshift(&mut rng) % 1024) as usize]
        } else {
            let good = codec::encode(&cmd).map_err(cfg_err)?;
            if a.bad_schema {
                with_schema(
                    &good,
                    u8::try_from(SCHEMA_VERSION).unwrap_or(1).saturating_add(1),
                )
            } else {
                good
            }
        };
        let copies = if a.replay { 2 } else { 1 };
        for _ in 0..copies {
            publisher
                .put(bytes.clone())
                .await
                .map_err(NodeError::zenoh)?;
        }
        sent += 1;
        if a.log_sends {
            line(&json!({
                "kind": "sent", "t_ns": clock.now_ns(), "seq": cmd.header.seq,
                "stamp_ns": stamp, "bytes": bytes.len(), "copies": copies,
            }));
        }
    }
    // Let the last batches leave before the session goes.
    tokio::time::sleep(Duration::from_millis(200)).await;
    line(&json!({"kind": "done", "sent": sent, "t_ns": clock.now_ns()}));
    session.close().await.map_err(NodeError::zenoh)?;
    Ok(())
}

/// Waits (up to 10 s) until `publisher` has a matching subscriber: a Zenoh peer sends a put
/// only where it knows one, so a burst before that would be lost, not refused.
async fn matched(publisher: &zenoh::pubsub::Publisher<'_>) -> Result<(), NodeError> {
    let end = tokio::time::Instant::now() + Duration::from_secs(10);
    loop {
        let status = publisher
            .matching_status()
            .await
            .map_err(NodeError::zenoh)?;
        if status.matching() {
            return Ok(());
        }
        if tokio::time::Instant::now() >= end {
            return Err(NodeError::Config(format!(
                "no subscriber of {} within 10 s",
                publisher.key_expr()
            )));
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

async fn estop(a: EstopArgs) -> Result<(), NodeError> {
    use handguide_protocol::msg::{EStop, EStopAction};
    let keys = KeySpace::new(&a.namespace).map_err(cfg_err)?;
    let node = NodeName::new(&a.node).map_err(cfg_err)?;
    let action = match a.action.as_str() {
        "engage" => EStopAction::Engage,
        "reset" => EStopAction::Reset,
        other => {
            return Err(cfg_err(format!(
                "--action {other}: expected engage or reset"
            )));
        }
    };
    let zconfig = a.zenoh.to_config(None).map_err(cfg_err)?;
    let session = zenoh::open(zconfig).await.map_err(NodeError::zenoh)?;
    let publisher = session
        .declare_publisher(keys.estop())
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .map_err(NodeError::zenoh)?;
    matched(&publisher).await?;
    // Stamped when sent: the receivers refuse stale requests.
    let clock = WallClock::new();
    // The sequence number is the Unix time in ms: a receiver tracking this source's
    // sequence sees each invocation's request as newer than the last one's.
    let now = clock.now_ns();
    let msg = EStop {
        header: Header::new(node, now / 1_000_000, now),
        action,
        reason: a.reason,
    };
    let bytes = codec::encode(&msg).map_err(cfg_err)?;
    publisher.put(bytes).await.map_err(NodeError::zenoh)?;
    tokio::time::sleep(Duration::from_millis(200)).await;
    line(&json!({"kind": "sent", "t_ns": clock.now_ns(), "action": a.action}));
    session.close().await.map_err(NodeError::zenoh)?;
    Ok(())
}

/// The `i`-th junk payload of a burst: random bytes, an oversize payload, a command with an
/// unknown schema version, a command cut short, in turn. None of them decodes as any message.
fn junk_payload(i: u64, rng: &mut u64) -> Vec<u8> {
    let cmd = CmdVel {
        header: Header::new(
            NodeName::new("junk").unwrap_or_else(|_| unreachable!("\"junk\" is a valid name")),
            i,
            xorshift(rng),
        ),
        source: CmdSource::Teleop,
        x_mps: 0.3,
        y_mps: 0.0,
        yaw_radps: 0.0,
    };
    let good = codec::encode(&cmd).unwrap_or_default();
    match i % 4 {
        0 => {
            let len = 1 + (xorshift(rng) % 200) as usize;
            // 0xff first: a CBOR "break" outside an indefinite item, never a valid start.
            std::iter::once(0xff)
                .chain((1..len).map(|_| xorshift(rng) as u8))
                .collect()
        }
        1 => vec![0xa1; codec::MAX_PAYLOAD_BYTES + 1 + (xorshift(rng) % 1024) as usize],
        2 => with_schema(
            &good,
            u8::try_from(SCHEMA_VERSION).unwrap_or(1).saturating_add(1),
        ),
        _ => good[..good.len() / 2].to_vec(),
    }
}

async fn junk(a: JunkArgs) -> Result<(), NodeError> {
    let keys = KeySpace::new(&a.namespace).map_err(cfg_err)?;
    if a.key.is_empty() || a.key.contains(['*', '$', '?', '#']) || a.key.starts_with('/') {
        return Err(cfg_err(format!(
            "--key {:?}: expected a concrete key under the namespace, e.g. cmd_vel/teleop",
            a.key
        )));
    }
    if !(a.rate_hz > 0.0 && a.rate_hz <= 10_000.0) {
        return Err(cfg_err("--rate-hz: expected (0, 10000]"));
    }
    let key = format!("{}/{}", keys.namespace(), a.key);
    let zconfig = a.zenoh.to_config(None).map_err(cfg_err)?;
    let session = zenoh::open(zconfig).await.map_err(NodeError::zenoh)?;
    let publisher = session
        .declare_publisher(key.clone())
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .map_err(NodeError::zenoh)?;
    matched(&publisher).await?;
    let clock = WallClock::new();
    let mut rng = a.seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / a.rate_hz));
    let mut sent = 0u64;
    while sent < a.count {
        tick.tick().await;
        publisher
            .put(junk_payload(sent, &mut rng))
            .await
            .map_err(NodeError::zenoh)?;
        sent += 1;
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    line(&json!({"kind": "junk_done", "key": key, "sent": sent, "t_ns": clock.now_ns()}));
    session.close().await.map_err(NodeError::zenoh)?;
    Ok(())
}

async fn watch(a: WatchArgs) -> Result<(), NodeError> {
    let keys = KeySpace::new(&a.namespace).map_err(cfg_err)?;
    let nodes = a
        .nodes
        .iter()
        .map(|n| NodeName::new(n).map_err(cfg_err))
        .collect::<Result<Vec<_>, _>>()?;
    let zconfig = a.zenoh.to_config(None).map_err(cfg_err)?;
    let session = zenoh::open(zconfig).await.map_err(NodeError::zenoh)?;
    let state = session
        .declare_subscriber(keys.base_state())
        .await
        .map_err(NodeError::zenoh)?;
    let diag = session
        .declare_subscriber(keys.diag_any())
        .await
        .map_err(NodeError::zenoh)?;
    let cmds = session
        .declare_subscriber(keys.cmd_vel_any())
        .await
        .map_err(NodeError::zenoh)?;
    let clock = WallClock::new();
    line(&json!({"kind": "ready", "t_ns": clock.now_ns()}));
    let end = tokio::time::sleep(a.duration_s.map_or(Duration::from_secs(86_400 * 365), |s| {
        Duration::from_secs_f64(s.max(0.0))
    }));
    tokio::pin!(end);
    loop {
        tokio::select! {
            s = state.recv_async() => {
                let Ok(s) = s else { break };
                let t = clock.now_ns();
                match codec::decode::<BaseState>(&s.payload().to_bytes()) {
                    Ok(b) => line(&json!({
                        "kind": "state", "t_ns": t, "stamp_ns": b.header.stamp_ns,
                        "speed_cmd_max": b.wheels.iter().map(|w| w.speed_cmd_mps.abs()).fold(0.0, f64::max),
                        "mode": format!("{:?}", b.mode),
                        "active": b.active_source.map(|c| c.as_str()),
                        "x_m": b.pose.x_m, "y_m": b.pose.y_m, "yaw_rad": b.pose.yaw_rad,
                        "odometry": b.odometry,
                        "wheel_fault": b.wheel_fault,
                    })),
                    Err(e) => line(&json!({"kind": "state_bad", "t_ns": t, "error": e.to_string()})),
                }
            }
            d = diag.recv_async() => {
                let Ok(d) = d else { break };
                let t = clock.now_ns();
                let from = d.key_expr().as_str().rsplit('/').next().unwrap_or("");
                if !nodes.iter().any(|n| n.as_str() == from) {
                    continue;
                }
                if let Ok(d) = codec::decode::<Diagnostics>(&d.payload().to_bytes()) {
                    let counters: serde_json::Map<String, serde_json::Value> = d
                        .counters
                        .iter()
                        .map(|c| (c.name.clone(), json!(c.value)))
                        .collect();
                    line(&json!({"kind": "diag", "node": from, "t_ns": t, "counters": counters}));
                }
            }
            c = cmds.recv_async() => {
                let Ok(c) = c else { break };
                let t = clock.now_ns();
                let bytes = c.payload().to_bytes();
                match codec::decode::<CmdVel>(&bytes) {
                    Ok(m) => line(&json!({
                        "kind": "cmd", "t_ns": t, "stamp_ns": m.header.stamp_ns,
                        "seq": m.header.seq, "x_mps": m.x_mps, "key": c.key_expr().as_str(),
                    })),
                    Err(e) => line(&json!({
                        "kind": "cmd_bad", "t_ns": t, "bytes": bytes.len(), "error": e.counter_name(),
                    })),
                }
            }
            _ = &mut end => break,
            _ = tokio::signal::ctrl_c() => break,
        }
    }
    session.close().await.map_err(NodeError::zenoh)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_junk_payload_is_refused_as_every_message_it_could_be_taken_for() {
        use handguide_protocol::msg::{CanFrames, EStop, JointState};
        let mut rng = 7u64;
        for i in 0..400 {
            let p = junk_payload(i, &mut rng);
            assert!(codec::decode::<CmdVel>(&p).is_err(), "payload {i} decoded");
            assert!(codec::decode::<EStop>(&p).is_err(), "payload {i} decoded");
            assert!(
                codec::decode::<JointState>(&p).is_err(),
                "payload {i} decoded"
            );
            assert!(
                codec::decode::<BaseState>(&p).is_err(),
                "payload {i} decoded"
            );
            assert!(
                codec::decode::<CanFrames>(&p).is_err(),
                "payload {i} decoded"
            );
        }
        // Same seed, same bytes.
        let (mut a, mut b) = (3u64, 3u64);
        assert_eq!(junk_payload(0, &mut a), junk_payload(0, &mut b));
    }

    #[test]
    fn bad_schema_rewrites_only_the_schema() {
        let cmd = CmdVel {
            header: Header::new(
                NodeName::new("guide").unwrap_or_else(|_| unreachable!()),
                7,
                1_000,
            ),
            source: CmdSource::Guide,
            x_mps: 0.2,
            y_mps: 0.0,
            yaw_radps: 0.0,
        };
        let good = codec::encode(&cmd).unwrap_or_default();
        assert!(codec::decode::<CmdVel>(&good).is_ok());
        let bad = with_schema(&good, 2);
        assert_eq!(bad.len(), good.len());
        let e = codec::decode::<CmdVel>(&bad)
            .err()
            .map(|e| e.counter_name());
        assert_eq!(
            e,
            Some(handguide_protocol::msg::diag::names::RX_UNKNOWN_SCHEMA)
        );
    }
}

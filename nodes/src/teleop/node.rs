//! The teleop node's async shell: a reader thread on the gamepad device (blocking reads of
//! a character device), the command tick, parameters.

use std::time::{Duration, Instant};

use handguide_protocol::keys::KeySpace;
use handguide_protocol::msg::diag::names;
use handguide_protocol::msg::{CmdSource, CmdVel, Diagnostics};
use handguide_protocol::{Header, NodeName};
use tokio::sync::mpsc;
use tokio::time::MissedTickBehavior;

use super::config::TeleopNodeConfig;
use super::core::TeleopCore;
use super::evdev::{GamepadSource, RawEvent};
use crate::io::{Counters, Publisher};
use crate::params::{ParamServer, load_robot, merge_counters};
use crate::runtime::{NodeContext, NodeError};

const MS: u64 = 1_000_000;

/// How the node ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TeleopExit {
    /// Commands published.
    pub commands: u64,
    /// Final counters.
    pub counters: Vec<(String, u64)>,
}

/// What the reader thread reports.
#[derive(Debug)]
enum DeviceMsg {
    Connected(String),
    Events(Vec<RawEvent>),
    Gone(String),
    NoDevice,
}

/// Looks for the gamepad, reads it until it fails, looks again; stops when the node is gone
/// (the channel closes).
fn reader_thread(
    mut source: impl GamepadSource,
    rescan: Duration,
    tx: mpsc::UnboundedSender<DeviceMsg>,
) {
    let mut said_none = false;
    loop {
        match source.open() {
            Some((name, mut dev)) => {
                said_none = false;
                if tx.send(DeviceMsg::Connected(name)).is_err() {
                    return;
                }
                loop {
                    match dev.read_events() {
                        Ok(evs) => {
                            if tx.send(DeviceMsg::Events(evs)).is_err() {
                                return;
                            }
                        }
                        Err(e) => {
                            if tx.send(DeviceMsg::Gone(e.to_string())).is_err() {
                                return;
                            }
                            break;
                        }
                    }
                }
            }
            None => {
                if !said_none {
                    said_none = true;
                    if tx.send(DeviceMsg::NoDevice).is_err() {
                        return;
                    }
                }
            }
        }
        std::thread::sleep(rescan);
        if tx.is_closed() {
            return;
        }
    }
}

/// Runs the teleop node until `ctx.shutdown`: reads the gamepad from `source`, publishes
/// `<ns>/cmd_vel/teleop` at `rate_hz` while a gamepad is attached and its enable button is
/// held (nothing otherwise), `<ns>/diag/<node>`, serves `<ns>/param/<node>` and holds
/// `<ns>/alive/<node>`. Without a gamepad it says so once and publishes nothing.
pub async fn run_teleop_node(
    config: TeleopNodeConfig,
    session: zenoh::Session,
    source: impl GamepadSource,
    mut ctx: NodeContext,
) -> Result<TeleopExit, NodeError> {
    let cfg_err = |e: &dyn std::fmt::Display| NodeError::Config(e.to_string());
    let keys = KeySpace::new(&config.namespace).map_err(|e| cfg_err(&e))?;
    let node = NodeName::new(&config.node).map_err(|e| cfg_err(&e))?;
    let robot = load_robot(config.robot.as_deref())?;
    let period = Duration::from_nanos(config.period_ns()?);
    let idle = (config.idle_timeout_ms > 0).then(|| config.idle_timeout_ms * MS);
    let mut core = TeleopCore::new(config.axes, robot.limits, idle);
    let clock = ctx.clock.clone();

    let mut cmd_pub =
        Publisher::<CmdVel>::declare(&session, keys.cmd_vel(CmdSource::Teleop), node.clone())
            .await
            .map_err(NodeError::zenoh)?;
    let mut diag_pub = Publisher::<Diagnostics>::declare(&session, keys.diag(&node), node.clone())
        .await
        .map_err(NodeError::zenoh)?;
    let mut params = ParamServer::declare(&session, &keys, &node)
        .await
        .map_err(NodeError::zenoh)?;
    let token = session
        .liveliness()
        .declare_token(keys.alive(&node))
        .await
        .map_err(NodeError::zenoh)?;

    let (tx, mut rx) = mpsc::unbounded_channel();
    let rescan = Duration::from_millis(config.rescan_ms.max(10));
    std::thread::Builder::new()
        .name("teleop-gamepad".into())
        .spawn(move || reader_thread(source, rescan, tx))
        .map_err(|e| NodeError::Config(format!("cannot start the gamepad reader: {e}")))?;
    tracing::info!(node = node.as_str(), device = %config.device, "teleop node running");

    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(MissedTickBehavior::Skip);
    let start = Instant::now();
    let diag_period = Duration::from_millis(config.diag_period_ms.max(10));
    let mut next_diag = start + diag_period;
    let mut loop_counters = Counters::default();
    let mut commands = 0u64;
    let mut reader_alive = true;

    loop {
        tokio::select! {
            biased;
            _ = ctx.shutdown.wait() => break,
            m = rx.recv(), if reader_alive => match m {
                Some(DeviceMsg::Connected(name)) => {
                    tracing::info!(device = %name, "gamepad attached (hold the enable button to drive)");
                    core.on_connected(clock.now_ns());
                }
                Some(DeviceMsg::Events(evs)) => core.on_events(&evs, clock.now_ns()),
                Some(DeviceMsg::Gone(reason)) => {
                    tracing::warn!(%reason, "gamepad gone: publishing nothing");
                    core.on_disconnected();
                }
                Some(DeviceMsg::NoDevice) => {
                    tracing::warn!("no gamepad attached: publishing nothing (will keep looking)");
                    core.on_disconnected();
                }
                None => {
                    reader_alive = false;
                    core.on_disconnected();
                }
            },
            q = params.recv() => {
                let Some(q) = q else { break };
                params.serve(q, &mut core, clock.now_ns()).await;
            }
            _ = tick.tick() => {
                let now = clock.now_ns();
                if let Some(t) = core.step(now) {
                    let cmd = CmdVel {
                        header: Header::new(node.clone(), 0, now),
                        source: CmdSource::Teleop,
                        x_mps: t.x_mps,
                        y_mps: t.y_mps,
                        yaw_radps: t.yaw_radps,
                    };
                    if cmd_pub.put(cmd, now).await.is_err() {
                        loop_counters.incr(names::TX_DROPPED);
                    } else {
                        commands += 1;
                    }
                }
                if Instant::now() >= next_diag {
                    next_diag += diag_period;
                    let d = diagnostics(&core, &params, &loop_counters, start, commands);
                    if diag_pub.put(d, now).await.is_err() {
                        loop_counters.incr(names::TX_DROPPED);
                    }
                }
            }
        }
    }
    drop(rx);
    let d = diagnostics(&core, &params, &loop_counters, start, commands);
    let all = d
        .counters
        .iter()
        .map(|c| (c.name.clone(), c.value))
        .collect();
    let _ = diag_pub.put(d, clock.now_ns()).await;
    drop(token);
    tracing::info!(commands, "teleop node stopped");
    Ok(TeleopExit {
        commands,
        counters: all,
    })
}

fn diagnostics(
    core: &TeleopCore,
    params: &ParamServer,
    loop_counters: &Counters,
    start: Instant,
    commands: u64,
) -> Diagnostics {
    let mut all = core.counters().clone();
    for (n, v) in loop_counters.iter() {
        all.add(n, v);
    }
    all.add("teleop.commands", commands);
    merge_counters(&mut all, &params.counters);
    all.to_diagnostics(
        start.elapsed().as_secs_f64(),
        &[("teleop.connected", if core.connected() { 1.0 } else { 0.0 })],
    )
}

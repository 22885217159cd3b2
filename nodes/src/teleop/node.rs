//! The teleop node's async shell: a reader thread on the gamepad device (blocking reads of
//! a character device), or, with `device = "sim"`, the simulator's gamepad on
//! `<ns>/sim/gamepad`; the command tick; parameters. The logic is [`TeleopLoop`]'s.

use std::time::Duration;

use handguide_cores::teleop::{SIM_GAMEPAD_WINDOW, TeleopCore, TeleopLoop};
use handguide_protocol::msg::{CmdSource, CmdVel};
use tokio::sync::mpsc;

use super::config::TeleopNodeConfig;
use super::evdev::{GamepadSource, RawEvent};
use crate::clock::lockstep::Ticker;
use crate::params::load_robot;
use crate::runtime::{NodeContext, NodeError};
use crate::shell::NodeShell;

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

/// Runs the teleop node until `ctx.shutdown`: reads the gamepad from `source` (or, with
/// `device = "sim"`, from `<ns>/sim/gamepad`, `source` unused), publishes
/// `<ns>/cmd_vel/teleop` at `rate_hz` while a gamepad is attached and its enable button is
/// held (nothing otherwise), `<ns>/diag/<node>`, serves `<ns>/param/<node>` and holds
/// `<ns>/alive/<node>`. Without a gamepad it says so once and publishes nothing.
pub async fn run_teleop_node(
    config: TeleopNodeConfig,
    session: zenoh::Session,
    source: impl GamepadSource,
    mut ctx: NodeContext,
) -> Result<TeleopExit, NodeError> {
    let robot = load_robot(config.robot.as_deref())?;
    let period = Duration::from_nanos(config.period_ns()?);
    let idle = (config.idle_timeout_ms > 0).then(|| config.idle_timeout_ms * MS);
    let mut teleop = TeleopLoop::new(
        TeleopCore::new(config.axes, robot.limits, idle),
        SIM_GAMEPAD_WINDOW,
    );
    let clock = ctx.clock.clone();
    let mut shell = NodeShell::open(
        &session,
        &config.namespace,
        &config.node,
        period,
        config.diag_period_ms,
    )
    .await?;
    let mut cmd_pub = shell
        .publisher::<CmdVel>(shell.keys().cmd_vel(CmdSource::Teleop))
        .await?;
    let simulated = config.device == "sim";
    let sim_sub = if simulated {
        Some(
            session
                .declare_subscriber(shell.keys().sim_gamepad())
                .await
                .map_err(NodeError::zenoh)?,
        )
    } else {
        None
    };
    let (tx, mut rx) = mpsc::unbounded_channel();
    let mut reader_alive = !simulated;
    if !simulated {
        let rescan = Duration::from_millis(config.rescan_ms.max(10));
        std::thread::Builder::new()
            .name("teleop-gamepad".into())
            .spawn(move || reader_thread(source, rescan, tx))
            .map_err(|e| NodeError::Config(format!("cannot start the gamepad reader: {e}")))?;
    }
    tracing::info!(node = shell.node().as_str(), device = %config.device, "teleop node running");

    // Wall-clock interval, or the simulator's steps in lockstep simulation.
    let mut tick = Ticker::new(&ctx.clock, period);
    let mut commands = 0u64;
    loop {
        tokio::select! {
            biased;
            _ = ctx.shutdown.wait() => break,
            s = async { sim_sub.as_ref()?.recv_async().await.ok() }, if simulated => {
                let Some(s) = s else { break };
                teleop.on_sim_gamepad(&s.payload().to_bytes(), clock.now_ns());
            }
            m = rx.recv(), if reader_alive => {
                let core = teleop.core_mut();
                match m {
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
                }
            }
            q = shell.params.recv() => {
                let Some(q) = q else { break };
                let now = clock.now_ns();
                shell.params.serve(q, teleop.core_mut(), now).await;
            }
            _ = tick.tick() => {
                shell.tick();
                let now = clock.now_ns();
                if let Some(cmd) = teleop.step(now)
                    && shell.put(&mut cmd_pub, cmd, now).await
                {
                    commands += 1;
                }
                if shell.diag_due() {
                    let g = [("teleop.connected", if teleop.core().connected() { 1.0 } else { 0.0 })];
                    shell.publish_diag(&crate::clock::lockstep::with_ticker_counters(counters(&teleop, commands), &tick), &g, now).await;
                }
            }
        }
    }
    drop(rx);
    let counters = shell
        .finish(
            &crate::clock::lockstep::with_ticker_counters(counters(&teleop, commands), &tick),
            clock.now_ns(),
        )
        .await;
    tracing::info!(commands, "teleop node stopped");
    Ok(TeleopExit { commands, counters })
}

fn counters(teleop: &TeleopLoop, commands: u64) -> handguide_cores::inbox::Counters {
    let mut all = teleop.counters();
    all.add("teleop.commands", commands);
    all
}

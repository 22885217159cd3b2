//! The arm node's async shell: CAN through the backend at the control rate, joint states
//! and diagnostics out, e-stop and parameter queries in.

use std::time::{Duration, Instant};

use handguide_protocol::NodeName;
use handguide_protocol::keys::KeySpace;
use handguide_protocol::msg::diag::names;
use handguide_protocol::msg::{ArmSide, Diagnostics, EStop, EStopAction, JointState};

use super::config::ArmNodeConfig;
use super::core::ArmCore;
use crate::can_backend::{CanBackend, CanEvent};
use crate::io::{Counters, FreshnessWindow, Inbox, Publisher, decode_counted};
use crate::params::{ParamServer, load_robot, merge_counters};
use crate::runtime::{NodeContext, NodeError};

const MS: u64 = 1_000_000;

/// How the node ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ArmExit {
    /// Control ticks run.
    pub ticks: u64,
    /// Final counters (including `loop.missed_periods`).
    pub counters: Vec<(String, u64)>,
}

/// Runs the arm node until `ctx.shutdown`: drives the configured arms' joint modules through
/// `can` (1 kHz loop, 200 Hz exchange), publishes `<ns>/torso/arm/<side>/joint_state` for each
/// arm under control, `<ns>/diag/<node>` every diagnostics period, obeys `<ns>/estop`, serves
/// `<ns>/param/<node>` and holds `<ns>/alive/<node>`. On shutdown every joint is sent to its
/// safe state before anything is undeclared.
pub async fn run_arm_node<B: CanBackend>(
    config: ArmNodeConfig,
    session: zenoh::Session,
    mut can: B,
    mut ctx: NodeContext,
) -> Result<ArmExit, NodeError> {
    let cfg_err = |e: &dyn std::fmt::Display| NodeError::Config(e.to_string());
    let keys = KeySpace::new(&config.namespace).map_err(|e| cfg_err(&e))?;
    let node = NodeName::new(&config.node).map_err(|e| cfg_err(&e))?;
    let robot = load_robot(config.robot.as_deref())?;
    let core_config = config.core_config()?;
    let period = Duration::from_nanos(core_config.period_ns);
    let mut core = ArmCore::new(&robot, core_config.clone()).map_err(|e| cfg_err(&e))?;
    let clock = ctx.clock.clone();

    let mut state_pub = Vec::new();
    for side in ArmSide::BOTH {
        state_pub.push(
            Publisher::<JointState>::declare(&session, keys.joint_state(side), node.clone())
                .await
                .map_err(NodeError::zenoh)?,
        );
    }
    let estop_sub = session
        .declare_subscriber(keys.estop())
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

    let mut reset_inbox = Inbox::<EStop>::new(FreshnessWindow {
        max_age_ns: config.max_age_ms.saturating_mul(MS),
        max_future_ns: config.max_future_ms.saturating_mul(MS),
    });
    let mut estop_counters = Counters::default();
    let mut loop_counters = Counters::default();
    let mut bus =
        crate::gauges::BusLoadMeter::new(handguide_protocol::can::schedule::IRL1_BITRATE_BPS);
    tracing::info!(
        node = node.as_str(),
        can = can.name(),
        arms = ?core_config.arms,
        control_hz = 1e9 / core_config.period_ns as f64,
        exchange_every = core_config.exchange_every,
        "arm node running"
    );

    // Wall-clock interval, or the simulator's steps in lockstep simulation.
    let mut tick = crate::sim_node::lockstep::Ticker::new(&ctx.clock, period);
    let start = Instant::now();
    let diag_period = Duration::from_millis(config.diag_period_ms.max(10));
    let mut meter = crate::gauges::LoopMeter::new(period, diag_period, start);
    let mut ticks = 0u64;

    loop {
        tokio::select! {
            biased;
            _ = ctx.shutdown.wait() => break,
            s = estop_sub.recv_async() => {
                let Ok(s) = s else { break };
                let bytes = s.payload().to_bytes();
                let Some(e) = decode_counted::<EStop>(&bytes, &mut estop_counters) else {
                    continue;
                };
                match e.action {
                    // Engage is obeyed whenever it decodes; the next tick sends the stop.
                    EStopAction::Engage => {
                        tracing::warn!(reason = %e.reason, "e-stop engaged: arms to their safe state");
                        core.on_estop(&e);
                    }
                    EStopAction::Reset => match reset_inbox.accept(&bytes, clock.now_ns(), &mut estop_counters) {
                        Ok(e) => {
                            tracing::info!("e-stop reset: joints started again");
                            core.on_estop(&e);
                        }
                        Err(err) => tracing::warn!(error = %err, "e-stop reset refused"),
                    },
                }
            }
            q = params.recv() => {
                let Some(q) = q else { break };
                params.serve(q, &mut core, clock.now_ns()).await;
            }
            _ = tick.tick() => {
                let now_i = Instant::now();
                let missed = meter.tick(now_i);
                if missed > 0 {
                    loop_counters.add(names::LOOP_MISSED_PERIODS, missed);
                }
                let now = clock.now_ns();
                match can.try_recv() {
                    Ok(events) => for ev in events {
                        match ev {
                            CanEvent::Frame(f) => {
                                bus.add([&f]);
                                core.on_can_frame(&f, now);
                            }
                            CanEvent::Error { bus_off, description } => {
                                tracing::warn!(%description, "CAN error frame");
                                core.on_can_error(bus_off);
                            }
                            CanEvent::Unsupported(_) => loop_counters.incr(names::CAN_RX_INVALID),
                        }
                    },
                    Err(e) => {
                        loop_counters.incr("can.rx_errors");
                        tracing::error!(error = %e, "CAN receive failed");
                    }
                }
                let out = core.tick(now);
                if !out.frames.is_empty() {
                    match can.send(&out.frames).await {
                        Ok(()) => bus.add(&out.frames),
                        Err(e) => {
                            loop_counters.incr("can.tx_errors");
                            tracing::error!(error = %e, "CAN send failed");
                        }
                    }
                }
                for js in out.joint_states {
                    let i = ArmSide::BOTH.iter().position(|s| *s == js.side).unwrap_or(0);
                    if state_pub[i].put(js, now).await.is_err() {
                        loop_counters.incr(names::TX_DROPPED);
                    }
                }
                ticks += 1;
                if meter.diag_due(now_i) {
                    let g = crate::gauges::window_gauges(meter.rate_hz(), None, Some(&mut bus), now);
                    let d = diagnostics(&core, &estop_counters, &params, &loop_counters, start, &g);
                    if diag_pub.put(d, now).await.is_err() {
                        loop_counters.incr(names::TX_DROPPED);
                    }
                }
            }
        }
    }

    // Safe state first, then tell the world and leave.
    let frames = core.shutdown_frames();
    for _ in 0..3 {
        if let Err(e) = can.send(&frames).await {
            tracing::error!(error = %e, "CAN send of the shutdown safe state failed");
        }
    }
    let d = diagnostics(
        &core,
        &estop_counters,
        &params,
        &loop_counters,
        start,
        &[(names::LOOP_RATE_HZ, meter.rate_hz())],
    );
    let all = d
        .counters
        .iter()
        .map(|c| (c.name.clone(), c.value))
        .collect();
    let _ = diag_pub.put(d, clock.now_ns()).await;
    drop(token);
    tracing::info!(ticks, "arm node stopped; joints sent to their safe state");
    Ok(ArmExit {
        ticks,
        counters: all,
    })
}

fn diagnostics(
    core: &ArmCore,
    estop_counters: &Counters,
    params: &ParamServer,
    loop_counters: &Counters,
    start: Instant,
    gauges: &[(&str, f64)],
) -> Diagnostics {
    let mut all = Counters::default();
    for (n, v) in estop_counters.iter() {
        all.add(&format!("estop.{n}"), v);
    }
    for (n, v) in core.counters().iter().chain(loop_counters.iter()) {
        all.add(n, v);
    }
    merge_counters(&mut all, &params.counters);
    all.to_diagnostics(start.elapsed().as_secs_f64(), gauges)
}

//! The arm node's async shell: CAN through the backend at the control rate, joint states
//! and diagnostics out, e-stop and parameter queries in. The logic is [`ArmLoop`]'s.

use std::time::Duration;

use handguide_cores::arm::{ArmCore, ArmLoop};
use handguide_cores::inbox::FreshnessWindow;
use handguide_protocol::msg::ArmSide;
use handguide_protocol::msg::JointState;

use super::config::ArmNodeConfig;
use crate::can_backend::{CanBackend, CanEvent};
use crate::clock::lockstep::Ticker;
use crate::params::load_robot;
use crate::runtime::{NodeContext, NodeError};
use crate::shell::NodeShell;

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
    let robot = load_robot(config.robot.as_deref())?;
    let core_config = config.core_config()?;
    let bus_load = config.bus_load(&robot)?;
    let period = Duration::from_nanos(core_config.period_ns);
    let core = ArmCore::new(&robot, core_config.clone()).map_err(NodeError::Config)?;
    let mut arm = ArmLoop::new(
        core,
        FreshnessWindow {
            max_age_ns: config.max_age_ms.saturating_mul(MS),
            max_future_ns: config.max_future_ms.saturating_mul(MS),
        },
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
    let mut state_pub = Vec::new();
    for side in ArmSide::BOTH {
        state_pub.push(
            shell
                .publisher::<JointState>(shell.keys().joint_state(side))
                .await?,
        );
    }
    let estop_sub = session
        .declare_subscriber(shell.keys().estop())
        .await
        .map_err(NodeError::zenoh)?;
    let mut bus =
        crate::gauges::BusLoadMeter::new(handguide_protocol::can::schedule::IRL1_BITRATE_BPS);
    tracing::info!(
        node = shell.node().as_str(),
        can = can.name(),
        arms = ?core_config.arms,
        control_hz = 1e9 / core_config.period_ns as f64,
        exchange_every = core_config.exchange_every,
        can_worst_case_load = bus_load,
        "arm node running"
    );

    // Wall-clock interval, or the simulator's steps in lockstep simulation.
    let mut tick = Ticker::new(&ctx.clock, period);
    let mut ticks = 0u64;
    // One output kept for the whole run: the core's tick reuses its buffers.
    let mut out = handguide_cores::arm::ArmTick::default();
    loop {
        tokio::select! {
            biased;
            _ = ctx.shutdown.wait() => break,
            s = estop_sub.recv_async() => {
                let Ok(s) = s else { break };
                arm.on_estop(&s.payload().to_bytes(), clock.now_ns());
            }
            q = shell.params.recv() => {
                let Some(q) = q else { break };
                let now = clock.now_ns();
                shell.params.serve(q, arm.core_mut(), now).await;
            }
            _ = tick.tick() => {
                shell.tick();
                let now = clock.now_ns();
                let events = match can.try_recv() {
                    Ok(events) => events,
                    Err(e) => {
                        shell.counters.incr("can.rx_errors");
                        tracing::error!(error = %e, "CAN receive failed");
                        Vec::new()
                    }
                };
                bus.add(events.iter().filter_map(|e| match e {
                    CanEvent::Frame(f) => Some(f),
                    _ => None,
                }));
                arm.step_into(events, now, &mut out);
                // In lockstep: the simulator may step the bus to the next frame's time without
                // waiting for this node (its joint states go to the guide, not the simulator).
                tick.promise_quiet_until(out.quiet_until_ns);
                if !out.frames.is_empty() {
                    match can.send(&out.frames).await {
                        Ok(()) => bus.add(&out.frames),
                        Err(e) => {
                            shell.counters.incr("can.tx_errors");
                            tracing::error!(error = %e, "CAN send failed");
                        }
                    }
                }
                for js in &out.joint_states {
                    let i = ArmSide::BOTH.iter().position(|s| *s == js.side).unwrap_or(0);
                    shell.put(&mut state_pub[i], js.clone(), now).await;
                }
                ticks += 1;
                if shell.diag_due() {
                    let g = crate::gauges::window_gauges(shell.rate_hz(), None, Some(&mut bus), now);
                    shell.publish_diag(&crate::clock::lockstep::with_ticker_counters(crate::can_backend::with_backend_counters(arm.counters(), &can), &tick), &g, now).await;
                }
            }
        }
    }

    // Safe state first, then tell the world and leave.
    let frames = arm.shutdown_frames();
    for _ in 0..3 {
        if let Err(e) = can.send(&frames).await {
            tracing::error!(error = %e, "CAN send of the shutdown safe state failed");
        }
    }
    let counters = shell
        .finish(
            &crate::clock::lockstep::with_ticker_counters(
                crate::can_backend::with_backend_counters(arm.counters(), &can),
                &tick,
            ),
            clock.now_ns(),
        )
        .await;
    tracing::info!(ticks, "arm node stopped; joints sent to their safe state");
    Ok(ArmExit { ticks, counters })
}

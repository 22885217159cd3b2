//! The base node's async shell: Zenoh in and out, CAN through the backend, the core in the
//! middle. One loop, readable top to bottom: e-stop, commands and the control tick. The
//! logic is [`BaseLoop`]'s.

use std::time::Duration;

use handguide_cores::base::{BaseCore, BaseLoop};
use handguide_cores::inbox::{Counters, FreshnessWindow};
use handguide_protocol::msg::BaseState;
use handguide_protocol::msg::diag::names;

use super::config::BaseNodeConfig;
use crate::can_backend::{CanBackend, CanEvent};
use crate::clock::lockstep::Ticker;
use crate::runtime::{NodeContext, NodeError};
use crate::shell::NodeShell;

const MS: u64 = 1_000_000;

/// How the node ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BaseExit {
    /// Control steps run.
    pub steps: u64,
    /// Final receive counters.
    pub counters: Vec<(String, u64)>,
}

/// The base's counters as reported: the loop's, with the reorientation count (a value,
/// not an increment).
fn counters(base: &BaseLoop) -> Counters {
    let mut all = base.counters();
    all.add(
        names::REORIENTATION_STOPS,
        base.core().reorientation_stops(),
    );
    all
}

/// Runs the base node until `ctx.shutdown`: subscribes to `<ns>/cmd_vel/*` and `<ns>/estop`,
/// publishes `<ns>/base/state` every step and `<ns>/diag/<node>` every diagnostics period,
/// holds the liveliness token `<ns>/alive/<node>`, and drives the wheels through `can`.
/// On shutdown it sends the stop batch (zero speed, headings held, power stages off) before
/// anything is undeclared.
pub async fn run_base_node<B: CanBackend>(
    config: BaseNodeConfig,
    session: zenoh::Session,
    mut can: B,
    mut ctx: NodeContext,
) -> Result<BaseExit, NodeError> {
    let cfg_err = |e: &dyn std::fmt::Display| NodeError::Config(e.to_string());
    let robot = config.robot().map_err(|e| cfg_err(&e))?;
    let core_config = config.core_config(&robot).map_err(|e| cfg_err(&e))?;
    let period = Duration::from_nanos(core_config.period_ns);
    let core = BaseCore::new(&robot, core_config).map_err(|e| cfg_err(&e))?;
    let mut base = BaseLoop::new(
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
    let cmd_sub = session
        .declare_subscriber(shell.keys().cmd_vel_any())
        .await
        .map_err(NodeError::zenoh)?;
    let estop_sub = session
        .declare_subscriber(shell.keys().estop())
        .await
        .map_err(NodeError::zenoh)?;
    let mut state_pub = shell
        .publisher::<BaseState>(shell.keys().base_state())
        .await?;
    let mut latency = crate::gauges::LatencyWindow::default();
    let mut bus =
        crate::gauges::BusLoadMeter::new(handguide_protocol::can::schedule::IRL1_BITRATE_BPS);
    tracing::info!(
        node = shell.node().as_str(),
        can = can.name(),
        period_ms = period.as_secs_f64() * 1e3,
        stop_bound_ms = base.core().config().stop_bound_ns() / MS,
        "base node running (stopped until fresh commands)"
    );

    // Wall-clock interval, or the simulator's steps in lockstep simulation.
    let mut tick = Ticker::new(&ctx.clock, period);
    let mut steps = 0u64;
    // One output kept for the whole run: the core's step reuses its buffers.
    let mut out = handguide_cores::base::BaseStepOut {
        frames: Vec::new(),
        state: base.core().state(),
    };
    loop {
        tokio::select! {
            biased;
            _ = ctx.shutdown.wait() => break,
            s = estop_sub.recv_async() => {
                let Ok(s) = s else { break };
                // A newly latched e-stop does not wait for the tick: stop now.
                if let Some(frames) = base.on_estop(&s.payload().to_bytes(), clock.now_ns())
                    && let Err(e) = can.send(&frames).await
                {
                    tracing::error!(error = %e, "CAN send failed");
                }
            }
            s = cmd_sub.recv_async() => {
                let Ok(s) = s else { break };
                let source = s.key_expr().as_str().rsplit('/').next().unwrap_or("");
                let now = clock.now_ns();
                if let Some(stamp) = base.on_cmd(source, &s.payload().to_bytes(), now) {
                    latency.record(stamp, now);
                }
            }
            q = shell.params.recv() => {
                let Some(q) = q else { break };
                let now = clock.now_ns();
                shell.params.serve(q, base.core_mut(), now).await;
            }
            _ = tick.tick() => {
                shell.tick();
                let events = match can.try_recv() {
                    Ok(events) => events,
                    Err(e) => {
                        tracing::error!(error = %e, "CAN receive failed");
                        Vec::new()
                    }
                };
                bus.add(events.iter().filter_map(|e| match e {
                    CanEvent::Frame(f) => Some(f),
                    _ => None,
                }));
                let now = clock.now_ns();
                base.step_into(events, now, &mut out);
                match can.send(&out.frames).await {
                    Ok(()) => bus.add(&out.frames),
                    Err(e) => {
                        shell.counters.incr("can.tx_errors");
                        tracing::error!(error = %e, "CAN send failed");
                    }
                }
                shell.put(&mut state_pub, out.state.clone(), now).await;
                steps += 1;
                if shell.diag_due() {
                    let mut g = crate::gauges::window_gauges(shell.rate_hz(), Some(&mut latency), Some(&mut bus), now);
                    g.push((
                        "base.wheel_fault_latched",
                        f64::from(u8::from(base.core().wheel_fault().is_some())),
                    ));
                    g.push((
                        "base.wheel_missing",
                        f64::from(u8::from(base.core().wheel_missing().is_some())),
                    ));
                    shell.publish_diag(&crate::clock::lockstep::with_ticker_counters(crate::can_backend::with_backend_counters(counters(&base), &can), &tick), &g, now).await;
                }
            }
        }
    }

    // Stop first, then tell the world and leave.
    let frames = base.shutdown_frames();
    for _ in 0..3 {
        if let Err(e) = can.send(&frames).await {
            tracing::error!(error = %e, "CAN send of the shutdown stop failed");
        }
    }
    let counters = shell
        .finish(
            &crate::clock::lockstep::with_ticker_counters(
                crate::can_backend::with_backend_counters(counters(&base), &can),
                &tick,
            ),
            clock.now_ns(),
        )
        .await;
    tracing::info!(steps, "base node stopped; wheels commanded to zero speed");
    Ok(BaseExit { steps, counters })
}

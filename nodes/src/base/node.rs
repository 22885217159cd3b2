//! The base node's async shell: Zenoh in and out, CAN through the backend, the core in the
//! middle. One loop, readable top to bottom: e-stop, commands and the control tick.

use std::time::{Duration, Instant};

use handguide_protocol::NodeName;
use handguide_protocol::keys::KeySpace;
use handguide_protocol::msg::diag::names;
use handguide_protocol::msg::{BaseState, CmdSource, CmdVel, Diagnostics, EStop, EStopAction};
use zenoh::sample::Sample;

use super::config::BaseNodeConfig;
use super::core::{BaseCore, WheelFault};
use crate::can_backend::{CanBackend, CanEvent};
use crate::io::{Counters, FreshnessWindow, Inbox, Publisher, decode_counted};
use crate::runtime::{NodeContext, NodeError};

const MS: u64 = 1_000_000;

/// How the node ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BaseExit {
    /// Control steps run.
    pub steps: u64,
    /// Final receive counters.
    pub counters: Vec<(String, u64)>,
}

struct Rx {
    window: FreshnessWindow,
    cmd: [Option<Inbox<CmdVel>>; 4],
    reset: Inbox<EStop>,
    cmd_counters: Counters,
    estop_counters: Counters,
    latency: crate::gauges::LatencyWindow,
}

impl Rx {
    fn on_cmd(&mut self, sample: &Sample, core: &mut BaseCore, now_ns: u64) {
        let key = sample.key_expr().as_str();
        let Some(source) = key
            .rsplit('/')
            .next()
            .and_then(|s| s.parse::<CmdSource>().ok())
        else {
            self.cmd_counters.incr("cmd_vel.unknown_source");
            return;
        };
        let i = CmdSource::ALL
            .iter()
            .position(|s| *s == source)
            .unwrap_or(0);
        let window = self.window;
        let inbox = self.cmd[i].get_or_insert_with(|| Inbox::new(window));
        let bytes = sample.payload().to_bytes();
        match inbox.accept(&bytes, now_ns, &mut self.cmd_counters) {
            Ok(cmd) if cmd.source == source => {
                self.latency.record(cmd.header.stamp_ns, now_ns);
                core.on_cmd(&cmd, now_ns);
            }
            Ok(_) => self.cmd_counters.incr("cmd_vel.source_mismatch"),
            Err(e) => tracing::debug!(key, error = %e, "command refused"),
        }
    }

    /// Engage is obeyed whenever it decodes (late or repeated is still a stop); a reset
    /// must pass the full freshness and sequence checks.
    fn on_estop(&mut self, sample: &Sample, core: &mut BaseCore, now_ns: u64) {
        let bytes = sample.payload().to_bytes();
        let Some(e) = decode_counted::<EStop>(&bytes, &mut self.estop_counters) else {
            return;
        };
        match e.action {
            EStopAction::Engage => {
                tracing::warn!(reason = %e.reason, from = %e.header.source.as_str(), "e-stop engaged");
                core.on_estop(&e);
            }
            EStopAction::Reset => {
                match self.reset.accept(&bytes, now_ns, &mut self.estop_counters) {
                    Ok(e) => {
                        tracing::info!(from = %e.header.source.as_str(), "e-stop reset");
                        core.on_estop(&e);
                    }
                    Err(err) => tracing::warn!(error = %err, "e-stop reset refused"),
                }
            }
        }
    }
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
    let keys = KeySpace::new(&config.namespace).map_err(|e| cfg_err(&e))?;
    let node = NodeName::new(&config.node).map_err(|e| cfg_err(&e))?;
    let robot = config.robot().map_err(|e| cfg_err(&e))?;
    let core_config = config.core_config(&robot).map_err(|e| cfg_err(&e))?;
    let period = Duration::from_nanos(core_config.period_ns);
    let mut core = BaseCore::new(&robot, core_config).map_err(|e| cfg_err(&e))?;
    let clock = ctx.clock.clone();

    let cmd_sub = session
        .declare_subscriber(keys.cmd_vel_any())
        .await
        .map_err(NodeError::zenoh)?;
    let estop_sub = session
        .declare_subscriber(keys.estop())
        .await
        .map_err(NodeError::zenoh)?;
    let mut state_pub = Publisher::<BaseState>::declare(&session, keys.base_state(), node.clone())
        .await
        .map_err(NodeError::zenoh)?;
    let mut diag_pub = Publisher::<Diagnostics>::declare(&session, keys.diag(&node), node.clone())
        .await
        .map_err(NodeError::zenoh)?;
    let mut params = crate::params::ParamServer::declare(&session, &keys, &node)
        .await
        .map_err(NodeError::zenoh)?;
    let token = session
        .liveliness()
        .declare_token(keys.alive(&node))
        .await
        .map_err(NodeError::zenoh)?;

    let window = FreshnessWindow {
        max_age_ns: config.max_age_ms.saturating_mul(MS),
        max_future_ns: config.max_future_ms.saturating_mul(MS),
    };
    let mut rx = Rx {
        window,
        cmd: [None, None, None, None],
        reset: Inbox::new(window),
        cmd_counters: Counters::default(),
        estop_counters: Counters::default(),
        latency: crate::gauges::LatencyWindow::default(),
    };
    let mut bus =
        crate::gauges::BusLoadMeter::new(handguide_protocol::can::schedule::IRL1_BITRATE_BPS);
    let mut loop_counters = Counters::default();
    tracing::info!(
        node = node.as_str(),
        can = can.name(),
        period_ms = period.as_secs_f64() * 1e3,
        stop_bound_ms = core.config().stop_bound_ns() / MS,
        "base node running (stopped until fresh commands)"
    );

    // Wall-clock interval, or the simulator's steps in lockstep simulation.
    let mut tick = crate::sim_node::lockstep::Ticker::new(&ctx.clock, period);
    let start = Instant::now();
    let diag_period = Duration::from_millis(config.diag_period_ms.max(10));
    let mut meter = crate::gauges::LoopMeter::new(period, diag_period, start);
    let mut steps = 0u64;

    loop {
        tokio::select! {
            biased;
            _ = ctx.shutdown.wait() => break,
            s = estop_sub.recv_async() => {
                let Ok(s) = s else { break };
                let was = core.estop_latched();
                rx.on_estop(&s, &mut core, clock.now_ns());
                if core.estop_latched() && !was {
                    // Do not wait for the tick: stop now.
                    let out = core.step(clock.now_ns());
                    if let Err(e) = can.send(&out.frames).await {
                        tracing::error!(error = %e, "CAN send failed");
                    }
                }
            }
            s = cmd_sub.recv_async() => {
                let Ok(s) = s else { break };
                rx.on_cmd(&s, &mut core, clock.now_ns());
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
                match can.try_recv() {
                    Ok(events) => for ev in events {
                        match ev {
                            CanEvent::Frame(f) => {
                                bus.add([&f]);
                                core.on_can_frame(&f);
                            }
                            CanEvent::Error { bus_off, description } => {
                                tracing::warn!(%description, "CAN error frame");
                                core.on_can_error(bus_off);
                            }
                            CanEvent::Unsupported(_) => loop_counters.incr(names::CAN_RX_INVALID),
                        }
                    },
                    Err(e) => tracing::error!(error = %e, "CAN receive failed"),
                }
                let now = clock.now_ns();
                let out = core.step(now);
                if out.refused {
                    tracing::error!("wheel command refused by the output check; stop sent");
                }
                match out.new_wheel_fault {
                    Some(WheelFault::Silent { node, silent_ns }) => tracing::warn!(
                        wheel_node = node.get(),
                        silent_ms = silent_ns / MS,
                        "wheel module silent: all wheels stopped, latched until an e-stop reset"
                    ),
                    Some(WheelFault::BusOff) => tracing::warn!(
                        "base CAN controller bus-off: all wheels stopped, latched until an \
                         e-stop reset"
                    ),
                    None => {}
                }
                match can.send(&out.frames).await {
                    Ok(()) => bus.add(&out.frames),
                    Err(e) => {
                        loop_counters.incr("can.tx_errors");
                        tracing::error!(error = %e, "CAN send failed");
                    }
                }
                if state_pub.put(core.state(), now).await.is_err() {
                    loop_counters.incr(names::TX_DROPPED);
                }
                steps += 1;
                if meter.diag_due(now_i) {
                    let g = crate::gauges::window_gauges(meter.rate_hz(), Some(&mut rx.latency), Some(&mut bus), now);
                    let d = diagnostics(&core, &rx, &params, &loop_counters, start, &g);
                    if diag_pub.put(d, now).await.is_err() {
                        loop_counters.incr(names::TX_DROPPED);
                    }
                }
            }
        }
    }

    // Stop first, then tell the world and leave.
    let frames = core.shutdown_frames();
    for _ in 0..3 {
        if let Err(e) = can.send(&frames).await {
            tracing::error!(error = %e, "CAN send of the shutdown stop failed");
        }
    }
    let d = diagnostics(
        &core,
        &rx,
        &params,
        &loop_counters,
        start,
        &[(names::LOOP_RATE_HZ, meter.rate_hz())],
    );
    let all: Vec<(String, u64)> = d
        .counters
        .iter()
        .map(|c| (c.name.clone(), c.value))
        .collect();
    let _ = diag_pub.put(d, clock.now_ns()).await;
    drop(token);
    tracing::info!(steps, "base node stopped; wheels commanded to zero speed");
    Ok(BaseExit {
        steps,
        counters: all,
    })
}

fn diagnostics(
    core: &BaseCore,
    rx: &Rx,
    params: &crate::params::ParamServer,
    loop_counters: &Counters,
    start: Instant,
    gauges: &[(&str, f64)],
) -> Diagnostics {
    let mut all = rx.cmd_counters.clone();
    for (n, v) in rx.estop_counters.iter() {
        all.add(&format!("estop.{n}"), v);
    }
    for (n, v) in core.counters().iter().chain(loop_counters.iter()) {
        all.add(n, v);
    }
    crate::params::merge_counters(&mut all, &params.counters);
    all.add(names::REORIENTATION_STOPS, 0);
    let reorientations = core.reorientation_stops();
    let mut d = all.to_diagnostics(
        start.elapsed().as_secs_f64(),
        &[
            gauges,
            &[(
                "base.wheel_fault_latched",
                f64::from(u8::from(core.wheel_fault().is_some())),
            )],
        ]
        .concat(),
    );
    if let Some(c) = d
        .counters
        .iter_mut()
        .find(|c| c.name == names::REORIENTATION_STOPS)
    {
        c.value = reorientations;
    }
    d
}

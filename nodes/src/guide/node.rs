//! The guide node's async shell: both arms' joint states in, wrenches and the guide's
//! velocity command out, parameters on the queryable. One loop: joint states, parameter
//! queries and the step tick.

use std::time::{Duration, Instant};

use handguide_protocol::NodeName;
use handguide_protocol::keys::KeySpace;
use handguide_protocol::msg::diag::names;
use handguide_protocol::msg::{ArmSide, ArmWrench, CmdSource, CmdVel, Diagnostics, JointState};
use zenoh::sample::Sample;

use super::config::GuideNodeConfig;
use super::core::GuideCore;
use crate::io::{Counters, FreshnessWindow, Inbox, Publisher};
use crate::params::ParamServer;
use crate::params::load_robot;
use crate::runtime::{NodeContext, NodeError};

const MS: u64 = 1_000_000;

/// How the node ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GuideExit {
    /// Steps run.
    pub steps: u64,
    /// Commands published.
    pub commands: u64,
    /// Final counters.
    pub counters: Vec<(String, u64)>,
}

struct Rx {
    inbox: [Inbox<JointState>; 2],
    counters: Counters,
    latency: crate::gauges::LatencyWindow,
}

impl Rx {
    fn on_joint_state(&mut self, i: usize, sample: &Sample, core: &mut GuideCore, now_ns: u64) {
        let bytes = sample.payload().to_bytes();
        match self.inbox[i].accept(&bytes, now_ns, &mut self.counters) {
            Ok(js) if js.side == ArmSide::BOTH[i] => {
                self.latency.record(js.header.stamp_ns, now_ns);
                core.on_joint_state(&js, now_ns);
            }
            Ok(_) => self.counters.incr("joint_state.side_mismatch"),
            Err(e) => tracing::debug!(key = %sample.key_expr(), error = %e, "joint state refused"),
        }
    }
}

/// Runs the guide node until `ctx.shutdown`: subscribes to both arms'
/// `<ns>/torso/arm/<side>/joint_state`, publishes `<ns>/torso/arm/<side>/wrench` for each
/// fresh arm and `<ns>/cmd_vel/guide` every step while at least one arm is fresh (nothing
/// while both are stale), `<ns>/diag/<node>` every diagnostics period, serves
/// `<ns>/param/<node>` and holds `<ns>/alive/<node>`.
pub async fn run_guide_node(
    config: GuideNodeConfig,
    session: zenoh::Session,
    mut ctx: NodeContext,
) -> Result<GuideExit, NodeError> {
    let cfg_err = |e: &dyn std::fmt::Display| NodeError::Config(e.to_string());
    let keys = KeySpace::new(&config.namespace).map_err(|e| cfg_err(&e))?;
    let node = NodeName::new(&config.node).map_err(|e| cfg_err(&e))?;
    let robot = load_robot(config.robot.as_deref())?;
    let core_config = config.core_config()?;
    let mut core = GuideCore::new(&robot, core_config).map_err(|e| cfg_err(&e))?;
    let period = Duration::from_nanos(core_config.period_ns);
    let clock = ctx.clock.clone();

    let sub_left = session
        .declare_subscriber(keys.joint_state(ArmSide::Left))
        .await
        .map_err(NodeError::zenoh)?;
    let sub_right = session
        .declare_subscriber(keys.joint_state(ArmSide::Right))
        .await
        .map_err(NodeError::zenoh)?;
    let mut cmd_pub =
        Publisher::<CmdVel>::declare(&session, keys.cmd_vel(CmdSource::Guide), node.clone())
            .await
            .map_err(NodeError::zenoh)?;
    let mut wrench_pub = [
        Publisher::<ArmWrench>::declare(&session, keys.wrench(ArmSide::Left), node.clone())
            .await
            .map_err(NodeError::zenoh)?,
        Publisher::<ArmWrench>::declare(&session, keys.wrench(ArmSide::Right), node.clone())
            .await
            .map_err(NodeError::zenoh)?,
    ];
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

    // A joint state older than the staleness limit is useless: refuse it at the door.
    let window = FreshnessWindow {
        max_age_ns: core_config.stale_ns,
        max_future_ns: config.max_future_ms.saturating_mul(MS),
    };
    let mut rx = Rx {
        inbox: [Inbox::new(window), Inbox::new(window)],
        latency: crate::gauges::LatencyWindow::default(),
        counters: Counters::default(),
    };
    let mut loop_counters = Counters::default();
    tracing::info!(
        node = node.as_str(),
        period_ms = period.as_secs_f64() * 1e3,
        stale_ms = core_config.stale_ns / MS,
        estimator = super::core::mode_name(core.estimator(ArmSide::Left).mode()),
        "guide node running (silent until fresh joint states)"
    );

    // Wall-clock interval, or the simulator's steps in lockstep simulation.
    let mut tick = crate::sim_node::lockstep::Ticker::new(&ctx.clock, period);
    let start = Instant::now();
    let diag_period = Duration::from_millis(config.diag_period_ms.max(10));
    let mut meter = crate::gauges::LoopMeter::new(period, diag_period, start);
    let (mut steps, mut commands) = (0u64, 0u64);
    let mut was_silent = true;

    loop {
        tokio::select! {
            biased;
            _ = ctx.shutdown.wait() => break,
            s = sub_left.recv_async() => {
                let Ok(s) = s else { break };
                rx.on_joint_state(0, &s, &mut core, clock.now_ns());
            }
            s = sub_right.recv_async() => {
                let Ok(s) = s else { break };
                rx.on_joint_state(1, &s, &mut core, clock.now_ns());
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
                let out = core.step(now);
                for (w, p) in out.wrenches.into_iter().zip(wrench_pub.iter_mut()) {
                    if let Some(w) = w
                        && p.put(w, now).await.is_err()
                    {
                        loop_counters.incr(names::TX_DROPPED);
                    }
                }
                match out.cmd {
                    Some(t) => {
                        if was_silent {
                            tracing::info!("fresh joint states: publishing guide commands");
                        }
                        was_silent = false;
                        let cmd = CmdVel {
                            header: handguide_protocol::Header::new(node.clone(), 0, now),
                            source: CmdSource::Guide,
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
                    None => {
                        if !was_silent {
                            tracing::warn!("both arms' joint states stale: no guide commands");
                        }
                        was_silent = true;
                    }
                }
                steps += 1;
                if meter.diag_due(now_i) {
                    let g = crate::gauges::window_gauges(meter.rate_hz(), Some(&mut rx.latency), None, now);
                    let d = diagnostics(&core, &rx, &params, &loop_counters, start, &g);
                    if diag_pub.put(d, now).await.is_err() {
                        loop_counters.incr(names::TX_DROPPED);
                    }
                }
            }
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
    let all = d
        .counters
        .iter()
        .map(|c| (c.name.clone(), c.value))
        .collect();
    let _ = diag_pub.put(d, clock.now_ns()).await;
    drop(token);
    tracing::info!(steps, commands, "guide node stopped");
    Ok(GuideExit {
        steps,
        commands,
        counters: all,
    })
}

fn diagnostics(
    core: &GuideCore,
    rx: &Rx,
    params: &ParamServer,
    loop_counters: &Counters,
    start: Instant,
    gauges: &[(&str, f64)],
) -> Diagnostics {
    let mut all = rx.counters.clone();
    for (n, v) in core.counters().iter().chain(loop_counters.iter()) {
        all.add(n, v);
    }
    crate::params::merge_counters(&mut all, &params.counters);
    all.to_diagnostics(start.elapsed().as_secs_f64(), gauges)
}

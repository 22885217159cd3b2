//! The guide node's async shell: both arms' joint states in, wrenches and the guide's
//! velocity command out, parameters on the queryable. One loop: joint states, parameter
//! queries and the step tick. The logic is [`GuideLoop`]'s.

use std::time::Duration;

use handguide_cores::guide::{GuideCore, GuideLoop, mode_name};
use handguide_cores::params::Params;
use handguide_protocol::msg::ParamValue;
use handguide_protocol::msg::{ArmSide, ArmWrench, CmdSource, CmdVel};
use handguide_protocol::robot::DEFAULT_GAIN_SET;

use super::config::GuideNodeConfig;
use crate::clock::lockstep::Ticker;
use crate::params::load_robot;
use crate::runtime::{NodeContext, NodeError};
use crate::shell::NodeShell;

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
    let robot = load_robot(config.robot.as_deref())?;
    let core_config = config.core_config()?;
    let mut core = GuideCore::new(&robot, core_config).map_err(NodeError::Config)?;
    if config.gain_set != DEFAULT_GAIN_SET {
        core.set_param(
            "guidance.gain_set",
            &ParamValue::Text(config.gain_set.clone()),
        )
        .map_err(|e| NodeError::Config(format!("`gain_set`: {e}")))?;
    }
    // A joint state older than the staleness limit is useless: the loop refuses it at the
    // door.
    let mut guide = GuideLoop::new(core, config.max_future_ms.saturating_mul(MS));
    let period = Duration::from_nanos(core_config.period_ns);
    let clock = ctx.clock.clone();
    let mut shell = NodeShell::open(
        &session,
        &config.namespace,
        &config.node,
        period,
        config.diag_period_ms,
    )
    .await?;
    let keys = shell.keys().clone();
    let sub = [
        session
            .declare_subscriber(keys.joint_state(ArmSide::Left))
            .await
            .map_err(NodeError::zenoh)?,
        session
            .declare_subscriber(keys.joint_state(ArmSide::Right))
            .await
            .map_err(NodeError::zenoh)?,
    ];
    let mut cmd_pub = shell
        .publisher::<CmdVel>(keys.cmd_vel(CmdSource::Guide))
        .await?;
    let mut wrench_pub = [
        shell
            .publisher::<ArmWrench>(keys.wrench(ArmSide::Left))
            .await?,
        shell
            .publisher::<ArmWrench>(keys.wrench(ArmSide::Right))
            .await?,
    ];
    let mut latency = crate::gauges::LatencyWindow::default();
    tracing::info!(
        node = shell.node().as_str(),
        period_ms = period.as_secs_f64() * 1e3,
        stale_ms = core_config.stale_ns / MS,
        estimator = mode_name(guide.core().estimator(ArmSide::Left).mode()),
        "guide node running (silent until fresh joint states)"
    );

    // Wall-clock interval, or the simulator's steps in lockstep simulation.
    let mut tick = Ticker::new(&ctx.clock, period);
    let (mut steps, mut commands) = (0u64, 0u64);
    loop {
        tokio::select! {
            biased;
            _ = ctx.shutdown.wait() => break,
            s = sub[0].recv_async() => {
                let Ok(s) = s else { break };
                let now = clock.now_ns();
                if let Some(stamp) = guide.on_joint_state(ArmSide::Left, &s.payload().to_bytes(), now) {
                    latency.record(stamp, now);
                }
            }
            s = sub[1].recv_async() => {
                let Ok(s) = s else { break };
                let now = clock.now_ns();
                if let Some(stamp) = guide.on_joint_state(ArmSide::Right, &s.payload().to_bytes(), now) {
                    latency.record(stamp, now);
                }
            }
            q = shell.params.recv() => {
                let Some(q) = q else { break };
                let now = clock.now_ns();
                shell.params.serve(q, guide.core_mut(), now).await;
            }
            _ = tick.tick() => {
                shell.tick();
                let now = clock.now_ns();
                let out = guide.step(now);
                for (w, p) in out.wrenches.into_iter().zip(wrench_pub.iter_mut()) {
                    if let Some(w) = w {
                        shell.put(p, w, now).await;
                    }
                }
                if let Some(cmd) = out.cmd
                    && shell.put(&mut cmd_pub, cmd, now).await
                {
                    commands += 1;
                }
                steps += 1;
                if shell.diag_due() {
                    let g = crate::gauges::window_gauges(shell.rate_hz(), Some(&mut latency), None, now);
                    shell.publish_diag(&crate::clock::lockstep::with_ticker_counters(guide.counters(), &tick), &g, now).await;
                }
            }
        }
    }
    let counters = shell
        .finish(
            &crate::clock::lockstep::with_ticker_counters(guide.counters(), &tick),
            clock.now_ns(),
        )
        .await;
    tracing::info!(steps, commands, "guide node stopped");
    Ok(GuideExit {
        steps,
        commands,
        counters,
    })
}

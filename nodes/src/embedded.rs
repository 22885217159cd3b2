//! `handguide sim`: the simulator and the arm, teleop, guide and base nodes in one process,
//! on one Zenoh session on loopback (peer, 127.0.0.1 only, multicast scouting off), talking
//! through it exactly as separate processes would (CAN through the tunnel, the simulator's
//! clock, lockstep by default; the teleop node reads the simulated gamepad): the same keys,
//! messages, subscribers, queryables and liveliness tokens, Zenoh delivering each put to
//! the session's own subscribers in the put itself. [`Sessions::PerNode`] gives each its own
//! session instead, linked over loopback TCP as the processes of a robot are (about a third
//! of the speed in lockstep: docs/PERFORMANCE.md).
//!
//! [`run_embedded_recorded`] (`handguide sim --save FILE.rrd`, feature `viz`) adds one more
//! loopback session: the monitor ([`crate::monitor`]), subscribed before the simulator
//! starts, recording what the nodes and the simulator publish (the simulator's truth
//! included) with the scenario's world and robot drawn static. The run is recorded through
//! the same messages a monitor on another machine would see, so the file shows the nodes'
//! behaviour, not the built-in runner's; it is complete when the function returns.

use std::sync::Arc;
use std::time::Instant;

use handguide_protocol::NodeName;
use handguide_protocol::keys::KeySpace;
use handguide_sim::runner::RunSummary;

use crate::arm::{ArmNodeConfig, run_arm_node};
use crate::base::{BaseNodeConfig, run_base_node};
use crate::can_backend::SimZenohCanBackend;
use crate::clock::lockstep::{DEFAULT_ORDER, LockstepClock};
use crate::clock::{Clock, ClockKind};
use crate::guide::{GuideNodeConfig, run_guide_node};
use crate::runtime::{NodeContext, NodeError, Shutdown, shutdown_pair};
use crate::sim_node::{Pacing, SimNodeConfig, run_sim_node};
use crate::teleop::{TeleopNodeConfig, run_teleop_node};
use crate::zenoh_config::{free_loopback_port, loopback_config};

/// What to run.
#[derive(Debug, Clone)]
pub struct EmbeddedOptions {
    /// Built-in scenario name or TOML file.
    pub scenario: String,
    /// Seed override.
    pub seed: Option<u64>,
    /// Pace to wall time instead of lockstep.
    pub realtime: bool,
    /// Zenoh namespace (distinct per concurrent run on one machine is not needed: nothing
    /// leaves the process's own loopback sessions, but tests use distinct ones anyway).
    pub namespace: String,
    /// One Zenoh session for every node, or one each.
    pub sessions: Sessions,
}

impl Default for EmbeddedOptions {
    fn default() -> Self {
        EmbeddedOptions {
            scenario: "doorway".into(),
            seed: None,
            realtime: false,
            namespace: "irl1".into(),
            sessions: Sessions::One,
        }
    }
}

/// How the embedded run's nodes reach each other through Zenoh.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Sessions {
    /// One session for the simulator and every node (the default): Zenoh delivers each put
    /// to the session's subscribers inside the put, in order, with no transport between.
    #[default]
    One,
    /// A session per node, a full mesh of loopback TCP links: every message crosses Zenoh's
    /// transport as between the processes of a robot.
    PerNode,
}

/// The outcome of an embedded run.
#[derive(Debug, Clone)]
pub struct EmbeddedRun {
    /// The simulator's summary.
    pub summary: RunSummary,
    /// Wall time of the run (sessions up to summary), s.
    pub wall_s: f64,
    /// What the recording monitor saw ([`run_embedded_recorded`]; `None` otherwise).
    #[cfg(feature = "viz")]
    pub monitor: Option<crate::monitor::MonitorStats>,
}

impl EmbeddedRun {
    /// Simulated over wall time.
    pub fn real_time_factor(&self) -> f64 {
        self.summary.duration_s / self.wall_s.max(1e-9)
    }
}

fn cfg(e: impl std::fmt::Display) -> NodeError {
    NodeError::Config(e.to_string())
}

/// What an embedded run does besides running (kept apart from [`EmbeddedOptions`], whose
/// fields callers list in full).
#[derive(Debug, Clone, Default)]
pub struct EmbeddedExtras {
    /// Record the run to this `.rrd` file through the in-process monitor (feature `viz`).
    pub save: Option<std::path::PathBuf>,
    /// Record every message of the run to this MCAP file (`handguide sim --mcap`; one more
    /// loopback session, subscribed before the simulator starts; docs/VISUALISATION.md).
    pub mcap: Option<std::path::PathBuf>,
    /// More endpoints the simulator's session listens on (`tcp/127.0.0.1:7447`), so that a
    /// `handguide monitor` (or any Zenoh peer) can join the run; Zenoh's gossip then connects
    /// it to the other nodes' loopback sessions.
    pub listen: Vec<String>,
    /// Stops the run from outside (Ctrl-C): the summary is then partial and says
    /// `interrupted`, the recording is flushed.
    pub interrupt: Option<Shutdown>,
    /// Run the ROS 2 bridge too (`handguide sim --ros2`; docs/ROS2.md): one more loopback
    /// session, on the simulator's clock, in the run's namespace.
    pub ros2: Option<crate::ros2::Ros2NodeConfig>,
}

/// Runs the scenario to its end with every node on loopback Zenoh.
pub async fn run_embedded(opts: EmbeddedOptions) -> Result<EmbeddedRun, NodeError> {
    run_embedded_with(opts, &EmbeddedExtras::default()).await
}

/// [`run_embedded`] with the monitor recording the run to the `.rrd` file `save` (time panel
/// on `sim_time`; rows carry `log_time` too). The file is complete when this returns.
#[cfg(feature = "viz")]
pub async fn run_embedded_recorded(
    opts: EmbeddedOptions,
    save: &std::path::Path,
) -> Result<EmbeddedRun, NodeError> {
    let extras = EmbeddedExtras {
        save: Some(save.to_owned()),
        ..EmbeddedExtras::default()
    };
    run_embedded_with(opts, &extras).await
}

/// How long the recording monitor waits for the simulator's summary after the run.
#[cfg(feature = "viz")]
const SUMMARY_WAIT: std::time::Duration = std::time::Duration::from_secs(5);

#[cfg(feature = "viz")]
async fn start_recorder(
    opts: &EmbeddedOptions,
    path: &std::path::Path,
    ports: &[u16],
) -> Result<(zenoh::Session, crate::monitor::RunningMonitor), NodeError> {
    use crate::monitor::{MonitorConfig, start_monitor};
    use crate::viz::{EventLevel, Sink, open_sink_on, paths, recording_name};
    let mut scenario =
        handguide_sim::scenario::Scenario::builtin_or_file(&opts.scenario).map_err(cfg)?;
    if let Some(seed) = opts.seed {
        scenario = scenario.with_seed(seed).map_err(cfg)?;
    }
    let rec = open_sink_on(
        &Sink::Save(path.to_owned()),
        &format!("{} (nodes)", recording_name(&scenario)),
        paths::SIM_TIME,
    )
    .map_err(cfg)?;
    let session = zenoh::open(loopback_config(None, ports).map_err(cfg)?)
        .await
        .map_err(NodeError::zenoh)?;
    let config = MonitorConfig {
        robot: scenario.robot.clone(),
        world: scenario.world.clone(),
        sim_time_from_start: true,
        ..MonitorConfig::new(&opts.namespace)
    };
    let monitor = start_monitor(&session, config, rec).await?;
    monitor.log_event(
        EventLevel::Info,
        &format!(
            "run start: scenario `{}` seed {} through the nodes ({}), up to {:.0} s",
            scenario.name(),
            scenario.seed,
            if opts.realtime {
                "realtime"
            } else {
                "lockstep"
            },
            scenario.file.duration_s
        ),
    );
    Ok((session, monitor))
}

/// The MCAP recording of an embedded run: its session and the task writing the file.
struct McapRun {
    session: zenoh::Session,
    stop: tokio::sync::oneshot::Sender<()>,
    task: tokio::task::JoinHandle<Result<u64, NodeError>>,
}

async fn start_mcap(
    namespace: &str,
    path: &std::path::Path,
    ports: &[u16],
) -> Result<McapRun, NodeError> {
    use crate::recording::{Recorder, record_from, subscribe};
    let mut recorder = Recorder::create(path)?;
    let session = zenoh::open(loopback_config(None, ports).map_err(cfg)?)
        .await
        .map_err(NodeError::zenoh)?;
    let sub = subscribe(&session, namespace).await?;
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let task = tokio::spawn(async move {
        let count = Arc::new(std::sync::atomic::AtomicU64::new(0));
        let recorded = record_from(&sub, &mut recorder, count, async move {
            let _ = stopped.await;
        })
        .await;
        // Finished whatever ended it: what was recorded is kept.
        let finished = recorder.finish()?;
        recorded.map(|_| finished)
    });
    Ok(McapRun {
        session,
        stop,
        task,
    })
}

/// [`run_embedded`] with [`EmbeddedExtras`]: recording, endpoints for outside peers.
pub async fn run_embedded_with(
    opts: EmbeddedOptions,
    extras: &EmbeddedExtras,
) -> Result<EmbeddedRun, NodeError> {
    let save = extras.save.as_deref();
    let sim_config = SimNodeConfig {
        namespace: opts.namespace.clone(),
        scenario: opts.scenario.clone(),
        seed: opts.seed,
        pacing: if opts.realtime {
            Pacing::Realtime
        } else {
            Pacing::Lockstep
        },
        ..SimNodeConfig::default()
    };
    // Scenario errors surface before any session is opened.
    let scenario = sim_config.scenario()?;
    crate::sim_node::log_advice(&scenario);
    let params = scenario.node_params();
    let hw = sim_config.hardware()?;
    let keys = KeySpace::new(&opts.namespace).map_err(cfg)?;

    // One session, or a full mesh on loopback: every session listens on its own port and
    // connects to all earlier ones. The monitor's, the recorder's and the bridge's sessions
    // connect to every port; `--listen` goes to the first.
    let names = ["sim", "arm", "teleop", "guide", "base"];
    let mut ports = Vec::new();
    let mut sessions: Vec<zenoh::Session> = Vec::new();
    for i in 0..names.len() {
        if opts.sessions == Sessions::One
            && let Some(first) = sessions.first()
        {
            sessions.push(first.clone());
            continue;
        }
        let port = free_loopback_port().map_err(cfg)?;
        let mut config = loopback_config(Some(port), &ports).map_err(cfg)?;
        if i == 0 && !extras.listen.is_empty() {
            let mut listen = vec![format!("tcp/127.0.0.1:{port}")];
            listen.extend(extras.listen.iter().cloned());
            let json = serde_json::to_string(&listen).map_err(cfg)?;
            config
                .insert_json5("listen/endpoints", &json)
                .map_err(cfg)?;
        }
        sessions.push(zenoh::open(config).await.map_err(NodeError::zenoh)?);
        ports.push(port);
    }
    #[cfg(feature = "viz")]
    let recorder = match save {
        Some(path) => Some(start_recorder(&opts, path, &ports).await?),
        None => None,
    };
    #[cfg(not(feature = "viz"))]
    if save.is_some() {
        return Err(NodeError::Config("--save needs the `viz` feature".into()));
    }
    let mcap = match &extras.mcap {
        Some(path) => Some(start_mcap(&opts.namespace, path, &ports).await?),
        None => None,
    };
    let (trigger, shutdown) = shutdown_pair();
    let ros2 = match &extras.ros2 {
        Some(config) => {
            // It listens too: a ROS 2 system joining through the simulator's `--listen`
            // learns this endpoint by gossip and takes the bridge's topics from it directly.
            let port = free_loopback_port().map_err(cfg)?;
            let session = zenoh::open(loopback_config(Some(port), &ports).map_err(cfg)?)
                .await
                .map_err(NodeError::zenoh)?;
            let config = crate::ros2::Ros2NodeConfig {
                namespace: opts.namespace.clone(),
                clock: ClockKind::Sim,
                ..config.clone()
            };
            config.validate()?;
            let task = tokio::spawn(crate::ros2::run_ros2_node(
                config,
                session.clone(),
                shutdown.clone(),
            ));
            Some((session, task))
        }
        None => None,
    };
    let start = Instant::now();
    let mut clocks: Vec<Arc<dyn Clock>> = Vec::new();
    for (name, session) in names.iter().zip(&sessions).skip(1) {
        let node = NodeName::new(name).map_err(cfg)?;
        clocks.push(
            LockstepClock::start(session, &keys, &node, &DEFAULT_ORDER)
                .await
                .map_err(NodeError::zenoh)?,
        );
    }
    let ctx = |i: usize| NodeContext {
        clock: clocks[i].clone(),
        shutdown: shutdown.clone(),
    };

    let arm_config = ArmNodeConfig {
        namespace: opts.namespace.clone(),
        clock: ClockKind::Sim,
        can: "sim:torso".into(),
        ..ArmNodeConfig::default()
    };
    let teleop_config = TeleopNodeConfig {
        namespace: opts.namespace.clone(),
        clock: ClockKind::Sim,
        device: "sim".into(),
        ..TeleopNodeConfig::default()
    };
    let guide_config = GuideNodeConfig {
        namespace: opts.namespace.clone(),
        clock: ClockKind::Sim,
        // With the ROS 2 bridge, the guide yields the base while nobody pulls, so a ROS 2
        // `cmd_vel` can drive the simulated robot (docs/ROS2.md, "Driving").
        hold_when_idle: extras.ros2.is_none(),
        ..GuideNodeConfig::default()
    };
    let base_config = BaseNodeConfig {
        namespace: opts.namespace.clone(),
        clock: ClockKind::Sim,
        can: "sim:base".into(),
        ..BaseNodeConfig::default()
    };
    let bus = |s: &str| handguide_protocol::BusName::new(s).map_err(cfg);
    let arm_can = SimZenohCanBackend::open(
        &sessions[1],
        &keys,
        bus("torso")?,
        NodeName::new("arm").map_err(cfg)?,
        clocks[0].clone(),
    )
    .await?;
    let base_can = SimZenohCanBackend::open(
        &sessions[4],
        &keys,
        bus("base")?,
        NodeName::new("base").map_err(cfg)?,
        clocks[3].clone(),
    )
    .await?;

    let arm = tokio::spawn(run_arm_node(
        arm_config,
        sessions[1].clone(),
        arm_can,
        ctx(0),
    ));
    let teleop_source = teleop_config.evdev_source();
    let teleop = tokio::spawn(run_teleop_node(
        teleop_config,
        sessions[2].clone(),
        teleop_source,
        ctx(1),
    ));
    let guide = tokio::spawn(run_guide_node(guide_config, sessions[3].clone(), ctx(2)));
    let base = tokio::spawn(run_base_node(
        base_config,
        sessions[4].clone(),
        base_can,
        ctx(3),
    ));
    // The simulator stops at the end of its scenario, or when interrupted from outside.
    let (sim_trigger, sim_shutdown) = shutdown_pair();
    if let Some(mut interrupt) = extras.interrupt.clone() {
        let t = sim_trigger.clone();
        tokio::spawn(async move {
            interrupt.wait().await;
            t.trigger();
        });
    }
    // A task of the runtime rather than the caller's `block_on`: on one worker (`handguide
    // sim` in lockstep) the simulator then shares the worker with the nodes, and a hop
    // between them wakes no thread.
    let sim_session = sessions[0].clone();
    let summary = match tokio::spawn(async move {
        run_sim_node(sim_config, sim_session, hw, &params, sim_shutdown).await
    })
    .await
    {
        Ok(s) => s,
        Err(e) => Err(NodeError::Config(format!(
            "the simulator's task failed: {e}"
        ))),
    };
    drop(sim_trigger);
    let wall_s = start.elapsed().as_secs_f64();
    #[cfg(feature = "viz")]
    if let Some((_, monitor)) = &recorder
        && summary.is_ok()
        && tokio::time::timeout(SUMMARY_WAIT, monitor.summary_logged())
            .await
            .is_err()
    {
        tracing::warn!("the recording monitor did not hear the run summary");
    }
    trigger.trigger();
    for (name, r) in [
        ("arm", arm.await.map(|r| r.map(|_| ()))),
        ("teleop", teleop.await.map(|r| r.map(|_| ()))),
        ("guide", guide.await.map(|r| r.map(|_| ()))),
        ("base", base.await.map(|r| r.map(|_| ()))),
    ] {
        match r {
            Ok(Ok(())) => {}
            Ok(Err(e)) => tracing::warn!(node = name, error = %e, "node ended with an error"),
            Err(e) => tracing::warn!(node = name, error = %e, "node task failed"),
        }
    }
    if let Some((session, task)) = ros2 {
        match task.await {
            Ok(Ok(exit)) => tracing::info!(counters = ?exit.counters, "ROS 2 bridge finished"),
            Ok(Err(e)) => tracing::warn!(error = %e, "the ROS 2 bridge ended with an error"),
            Err(e) => tracing::warn!(error = %e, "the ROS 2 bridge task failed"),
        }
        let _ = session.close().await;
    }
    #[cfg(feature = "viz")]
    let monitor = match recorder {
        Some((session, monitor)) => {
            let stats = monitor.stop().await;
            let _ = session.close().await;
            Some(stats?)
        }
        None => None,
    };
    if let Some(m) = mcap {
        let _ = m.stop.send(());
        let n = m
            .task
            .await
            .map_err(|e| NodeError::Config(format!("the MCAP recording task failed: {e}")))??;
        tracing::info!(messages = n, "MCAP recording finished");
        let _ = m.session.close().await;
    }
    for s in sessions {
        let _ = s.close().await;
    }
    Ok(EmbeddedRun {
        summary: summary?,
        wall_s,
        #[cfg(feature = "viz")]
        monitor,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use handguide_cores::inbox::FreshnessWindow;
    use handguide_protocol::robot::RobotDescription;
    use handguide_sim::runner::StackConfig;

    const MS: u64 = 1_000_000;

    fn window(max_age_ms: u64, max_future_ms: u64) -> FreshnessWindow {
        FreshnessWindow {
            max_age_ns: max_age_ms * MS,
            max_future_ns: max_future_ms * MS,
        }
    }

    /// The in-process runner's cores are configured as the nodes are by default (what
    /// `handguide sim` runs) and by the simulation configs (`deploy/nodes/*-sim.toml`, what
    /// the multi-process run starts): one stack, whichever way it runs.
    #[test]
    fn the_runners_cores_are_configured_as_the_nodes() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        std::env::set_current_dir(root).unwrap();
        let robot = RobotDescription::irl1();
        let s = StackConfig::default();
        let d = |f: &str| root.join("deploy/nodes").join(f);
        for arm in [
            ArmNodeConfig::default(),
            ArmNodeConfig::load(&d("arm-sim.toml")).unwrap(),
        ] {
            assert_eq!(arm.core_config().unwrap(), s.arm);
            assert_eq!(
                window(arm.max_age_ms, arm.max_future_ms),
                s.arm_estop_window
            );
        }
        for guide in [
            GuideNodeConfig::default(),
            GuideNodeConfig::load(&d("guide-sim.toml")).unwrap(),
        ] {
            assert_eq!(guide.core_config().unwrap(), s.guide);
            assert_eq!(guide.max_future_ms * MS, s.guide_max_future_ns);
        }
        for base in [
            BaseNodeConfig::default(),
            BaseNodeConfig::load(&d("base-sim.toml")).unwrap(),
        ] {
            assert_eq!(
                base.core_config(&robot).unwrap(),
                handguide_cores::base::BaseCoreConfig::for_robot(&robot).unwrap()
            );
            assert_eq!(window(base.max_age_ms, base.max_future_ms), s.base_window);
            assert_eq!(base.robot().unwrap(), robot);
        }
        for teleop in [
            TeleopNodeConfig::default(),
            TeleopNodeConfig::load(&d("teleop-sim.toml")).unwrap(),
        ] {
            assert_eq!(teleop.period_ns().unwrap(), s.teleop_period_ns);
            assert_eq!(teleop.idle_timeout_ms, 0);
            assert_eq!(teleop.axes, handguide_cores::teleop::AxisMap::default());
        }
        assert_eq!(
            TeleopNodeConfig::load(&d("teleop-sim.toml"))
                .unwrap()
                .device,
            "sim"
        );
    }
}

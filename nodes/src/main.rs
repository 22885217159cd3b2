//! `handguide`: the node programs and tools.
//!
//! ```text
//! handguide node base --config deploy/nodes/base.toml [--zenoh-config F] [--mode peer]
//!                     [--connect EP]... [--listen EP]... [--no-multicast-scouting]
//! handguide node arm    --config deploy/nodes/arm.toml    [zenoh flags]
//! handguide node guide  --config deploy/nodes/guide.toml  [zenoh flags]
//! handguide node teleop --config deploy/nodes/teleop.toml [zenoh flags]
//! handguide node sim    --config deploy/nodes/sim.toml [--scenario S] [--seed N]
//!                       [--summary FILE] [--realtime] [zenoh flags]
//! handguide sim [--scenario S] [--seed N] [--operator guide|gamepad] [--summary FILE]
//!               [--save FILE.rrd] [--mcap FILE.mcap] [--listen EP] [--realtime] [--ros2]
//!               (everything embedded on loopback)
//! handguide record --mcap FILE [--namespace NS] [--duration-s S] [zenoh flags]
//! handguide replay FILE [--speed X|inf] [--namespace NS] [--wait-s S] [zenoh flags]
//! handguide ros2 --config deploy/nodes/ros2.toml [--accept-cmd-vel] [zenoh flags]
//! handguide monitor [--namespace NS] (--spawn | --connect URL | --save FILE.rrd)
//!                   [--duration-s S] [--scenario S] [--zenoh-config F] [--zenoh-connect EP]...
//! ```

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use clap::{Parser, Subcommand};
use handguide::arm::{ArmNodeConfig, run_arm_node};
use handguide::base::{BaseNodeConfig, run_base_node};
use handguide::can_backend::{
    AnyCanBackend, CanBackendSpec, IdealWheelsBackend, LoopbackBackend, SimZenohCanBackend,
    SocketCanBackend,
};
use handguide::clock::{Clock, ClockKind, WallClock};
use handguide::guide::{GuideNodeConfig, run_guide_node};
use handguide::runtime::{NodeContext, NodeError, shutdown_pair, trigger_on_signals};
use handguide::teleop::{TeleopNodeConfig, run_teleop_node};
use handguide::zenoh_config::ZenohArgs;
use handguide_protocol::NodeName;
use handguide_protocol::keys::KeySpace;

mod tool;

#[derive(Parser, Debug)]
#[command(
    name = "handguide",
    version,
    about = "Hand-guiding stack for IRL-1 over Zenoh"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run one node (a process of its own in deployment).
    Node {
        #[command(subcommand)]
        node: NodeCommand,
    },
    /// Run the simulator and the arm, teleop, guide and base nodes in one process (Zenoh
    /// on loopback, lockstep unless --realtime), print the run's summary (stdout; logs go to
    /// stderr). Ctrl-C stops it with a partial summary marked interrupted (exit status 130).
    Sim(SimArgs),
    /// Show a robot's Zenoh namespace (real or simulated) in rerun: spawn a viewer, stream
    /// to one over gRPC, or save an .rrd; until SIGINT/SIGTERM or --duration-s.
    #[cfg(feature = "viz")]
    Monitor(MonitorArgs),
    /// Record every message of a namespace to an MCAP file (one channel per key, CBOR
    /// payloads as on the wire) until SIGINT/SIGTERM or --duration-s; the file is finished
    /// either way.
    Record {
        /// The MCAP file to write (replaced if it exists).
        #[arg(long, value_name = "FILE")]
        mcap: PathBuf,
        /// Key space namespace to record (`<ns>/**`).
        #[arg(long, default_value = "irl1")]
        namespace: String,
        /// Stop after this many seconds.
        #[arg(long, value_name = "S")]
        duration_s: Option<f64>,
        #[command(flatten)]
        zenoh: ZenohArgs,
    },
    /// Publish an MCAP recording back, each message on its key with its payload unchanged,
    /// at the recorded pace (or --speed times it; `inf`: no waiting).
    Replay {
        /// The MCAP file (from `handguide record`).
        file: PathBuf,
        /// Pace: 1 is as recorded, 10 ten times faster, `inf` as fast as possible.
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Publish into this namespace instead of the recorded one.
        #[arg(long, value_name = "NS")]
        namespace: Option<String>,
        /// Wait up to this long for a subscriber of every recorded key before the first
        /// message (keys nobody subscribes are replayed all the same).
        #[arg(long, default_value_t = 2.0, value_name = "S")]
        wait_s: f64,
        #[command(flatten)]
        zenoh: ZenohArgs,
    },
    /// Republish the robot's state as ROS 2 topics the way rmw_zenoh does (odometry, TF, joint
    /// states, hand wrenches), and optionally take a ROS 2 `cmd_vel` as the `nav` command
    /// source (docs/ROS2.md); until SIGINT/SIGTERM.
    Ros2 {
        /// Bridge config file.
        #[arg(long, default_value = "deploy/nodes/ros2.toml")]
        config: PathBuf,
        /// Forward `cmd_vel` (overrides the config's `accept_cmd_vel`).
        #[arg(long)]
        accept_cmd_vel: bool,
        #[command(flatten)]
        zenoh: ZenohArgs,
    },
    /// Bring-up and test tools (a velocity-command publisher, a base watcher).
    Tool {
        #[command(subcommand)]
        tool: tool::ToolCommand,
    },
}

#[derive(Subcommand, Debug)]
enum NodeCommand {
    /// The base node: command mux, limits, watchdog, e-stop, steering, wheels on CAN.
    Base {
        /// Node config file.
        #[arg(long, default_value = "deploy/nodes/base.toml")]
        config: PathBuf,
        #[command(flatten)]
        zenoh: ZenohArgs,
    },
    /// The arm node: both arms' joint modules on CAN, impedance + gravity, joint states.
    Arm {
        /// Node config file.
        #[arg(long, default_value = "deploy/nodes/arm.toml")]
        config: PathBuf,
        #[command(flatten)]
        zenoh: ZenohArgs,
    },
    /// The guide node: joint states → force estimates → guide velocity command.
    Guide {
        /// Node config file.
        #[arg(long, default_value = "deploy/nodes/guide.toml")]
        config: PathBuf,
        #[command(flatten)]
        zenoh: ZenohArgs,
    },
    /// The teleop node: an evdev gamepad (Logitech F710) → teleop velocity command.
    Teleop {
        /// Node config file.
        #[arg(long, default_value = "deploy/nodes/teleop.toml")]
        config: PathBuf,
        #[command(flatten)]
        zenoh: ZenohArgs,
    },
    /// The simulator as a node: plants, people, the CAN bus and its devices.
    Sim {
        /// Node config file.
        #[arg(long, default_value = "deploy/nodes/sim.toml")]
        config: PathBuf,
        /// Scenario override: a built-in name or a TOML file.
        #[arg(short, long, value_name = "NAME|FILE")]
        scenario: Option<String>,
        /// Seed override.
        #[arg(long, value_name = "N")]
        seed: Option<u64>,
        /// Pace to wall time instead of lockstep.
        #[arg(long)]
        realtime: bool,
        /// Write the summary JSON to FILE.
        #[arg(long, value_name = "FILE")]
        summary: Option<PathBuf>,
        #[command(flatten)]
        zenoh: ZenohArgs,
    },
}

/// Exit status of a run stopped by SIGINT or SIGTERM (the shell's 128 + SIGINT).
const EXIT_INTERRUPTED: u8 = 130;

/// A run stopped from outside: its partial summary was printed.
#[derive(Debug)]
struct Interrupted;

fn main() -> ExitCode {
    // Logs go to stderr, so stdout holds the result alone (`handguide sim > run.txt`).
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    let cli = Cli::parse();
    let mut builder = tokio::runtime::Builder::new_multi_thread();
    // The embedded run in lockstep on one session is a chain of tasks that wait for each
    // other in turn: on one worker each hop is a queue push and no thread is woken
    // (docs/PERFORMANCE.md, "One Zenoh session for the embedded run").
    if let Command::Sim(args) = &cli.command
        && !args.realtime
        && args.sessions == handguide::embedded::Sessions::One
    {
        builder.worker_threads(1);
    }
    let runtime = match builder.enable_all().build() {
        Ok(r) => r,
        Err(e) => {
            tracing::error!(error = %e, "cannot start the tokio runtime");
            return ExitCode::FAILURE;
        }
    };
    match runtime.block_on(run(cli)) {
        Ok(Ok(())) => ExitCode::SUCCESS,
        Ok(Err(Interrupted)) => ExitCode::from(EXIT_INTERRUPTED),
        Err(e) => {
            tracing::error!(error = %e, "exiting");
            ExitCode::FAILURE
        }
    }
}

async fn run(cli: Cli) -> Result<Result<(), Interrupted>, NodeError> {
    match cli.command {
        Command::Sim(args) => embedded_sim(args).await,
        Command::Node {
            node:
                NodeCommand::Sim {
                    config,
                    scenario,
                    seed,
                    realtime,
                    summary,
                    zenoh,
                },
        } => sim_node(config, scenario, seed, realtime, summary, zenoh).await,
        other => run_other(other).await.map(Ok),
    }
}

async fn run_other(command: Command) -> Result<(), NodeError> {
    match command {
        Command::Node {
            node: NodeCommand::Base { config, zenoh },
        } => base(config, zenoh).await,
        Command::Node {
            node: NodeCommand::Arm { config, zenoh },
        } => arm(config, zenoh).await,
        Command::Node {
            node: NodeCommand::Guide { config, zenoh },
        } => guide(config, zenoh).await,
        Command::Node {
            node: NodeCommand::Teleop { config, zenoh },
        } => teleop(config, zenoh).await,
        #[cfg(feature = "viz")]
        Command::Monitor(args) => monitor(args).await,
        Command::Tool { tool } => tool::run(tool).await,
        Command::Ros2 {
            config,
            accept_cmd_vel,
            zenoh,
        } => ros2(config, accept_cmd_vel, zenoh).await,
        Command::Record {
            mcap,
            namespace,
            duration_s,
            zenoh,
        } => record(mcap, namespace, duration_s, zenoh).await,
        Command::Replay {
            file,
            speed,
            namespace,
            wait_s,
            zenoh,
        } => replay(file, speed, namespace, wait_s, zenoh).await,
        Command::Sim(_)
        | Command::Node {
            node: NodeCommand::Sim { .. },
        } => Err(NodeError::Config("the simulator runs through `run`".into())),
    }
}

async fn base(config_path: PathBuf, zenoh_args: ZenohArgs) -> Result<(), NodeError> {
    let config = BaseNodeConfig::load(&config_path).map_err(config_err)?;
    let session = open_session(&zenoh_args, config.zenoh.as_deref()).await?;
    let keys = KeySpace::new(&config.namespace).map_err(config_err)?;
    let node = NodeName::new(&config.node).map_err(config_err)?;
    let ctx = node_context(config.clock, &session, &keys, &config.node).await?;
    let spec = config.can_spec().map_err(config_err)?;
    let can = open_can(spec, &session, &keys, &node, ctx.clock.clone()).await?;
    let exit = run_base_node(config, session.clone(), can, ctx).await?;
    tracing::info!(steps = exit.steps, "base node exited");
    session.close().await.map_err(NodeError::zenoh)?;
    Ok(())
}

/// `handguide ros2`: the ROS 2 bridge until a signal.
async fn ros2(
    config_path: PathBuf,
    accept_cmd_vel: bool,
    zenoh_args: ZenohArgs,
) -> Result<(), NodeError> {
    use handguide::ros2::{Ros2NodeConfig, run_ros2_node};
    let mut config = Ros2NodeConfig::load(&config_path)?;
    config.accept_cmd_vel |= accept_cmd_vel;
    let session = open_session(&zenoh_args, config.zenoh.as_deref()).await?;
    let (trigger, shutdown) = shutdown_pair();
    trigger_on_signals(trigger).map_err(|e| NodeError::Config(e.to_string()))?;
    let exit = run_ros2_node(config, session.clone(), shutdown).await?;
    tracing::info!(counters = ?exit.counters, "ROS 2 bridge exited");
    session.close().await.map_err(NodeError::zenoh)?;
    Ok(())
}

/// `handguide record`: the namespace into an MCAP file until a signal or the duration.
async fn record(
    path: PathBuf,
    namespace: String,
    duration_s: Option<f64>,
    zenoh_args: ZenohArgs,
) -> Result<(), NodeError> {
    use handguide::recording::{Recorder, record};
    let keys = KeySpace::new(&namespace).map_err(config_err)?;
    if let Some(d) = duration_s
        && !(d.is_finite() && d >= 0.0)
    {
        return Err(NodeError::Config(format!(
            "--duration-s {d}: must be a finite number of seconds ≥ 0"
        )));
    }
    let mut recorder = Recorder::create(&path)?;
    let session = open_session(&zenoh_args, None).await?;
    let (trigger, mut shutdown) = shutdown_pair();
    trigger_on_signals(trigger).map_err(|e| NodeError::Config(e.to_string()))?;
    let stop = async move {
        match duration_s {
            Some(d) => tokio::select! {
                _ = shutdown.wait() => {}
                _ = tokio::time::sleep(std::time::Duration::from_secs_f64(d)) => {}
            },
            None => shutdown.wait().await,
        }
    };
    tracing::info!(file = %path.display(), namespace = keys.namespace(), "recording");
    let count = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let result = record(&session, keys.namespace(), &mut recorder, count, stop).await;
    // Finish the file whatever ended the recording: what was recorded is kept.
    let n = recorder.finish()?;
    tracing::info!(messages = n, file = %path.display(), "recording finished");
    session.close().await.map_err(NodeError::zenoh)?;
    result.map(|_| ())
}

/// `handguide replay`: a recording published back at its pace.
async fn replay(
    path: PathBuf,
    speed: f64,
    namespace: Option<String>,
    wait_s: f64,
    zenoh_args: ZenohArgs,
) -> Result<(), NodeError> {
    if !(wait_s.is_finite() && wait_s >= 0.0) {
        return Err(NodeError::Config(format!(
            "--wait-s {wait_s}: must be a finite number of seconds ≥ 0"
        )));
    }
    if speed.is_nan() || speed <= 0.0 {
        return Err(NodeError::Config(format!(
            "--speed {speed}: must be > 0 (1 as recorded, inf as fast as possible)"
        )));
    }
    if let Some(ns) = &namespace {
        KeySpace::new(ns).map_err(config_err)?;
    }
    let recorded = handguide::recording::read(&path)?;
    let session = open_session(&zenoh_args, None).await?;
    let (trigger, mut shutdown) = shutdown_pair();
    trigger_on_signals(trigger).map_err(|e| NodeError::Config(e.to_string()))?;
    let sent = handguide::recording::replay(
        &session,
        &recorded,
        speed,
        namespace.as_deref(),
        std::time::Duration::from_secs_f64(wait_s),
        async move { shutdown.wait().await },
    )
    .await?;
    tracing::info!(sent, of = recorded.len(), file = %path.display(), "replay finished");
    session.close().await.map_err(NodeError::zenoh)?;
    Ok(())
}

/// Opens the Zenoh session of a node: its config's file (or the flag's) plus the flags.
async fn open_session(
    zenoh_args: &ZenohArgs,
    default_file: Option<&std::path::Path>,
) -> Result<zenoh::Session, NodeError> {
    let zconfig = zenoh_args
        .to_config(default_file)
        .map_err(|e| NodeError::Config(e.to_string()))?;
    zenoh::open(zconfig).await.map_err(NodeError::zenoh)
}

/// The node's clock and shutdown context (SIGINT/SIGTERM trigger the shutdown).
async fn node_context(
    kind: ClockKind,
    session: &zenoh::Session,
    keys: &KeySpace,
    node: &str,
) -> Result<NodeContext, NodeError> {
    let clock: Arc<dyn Clock> = match kind {
        ClockKind::Wall => Arc::new(WallClock::new()),
        // The simulator's clock, taking part in lockstep (docs/NODES.md).
        ClockKind::Sim => {
            let node = NodeName::new(node).map_err(config_err)?;
            handguide::clock::lockstep::LockstepClock::start(
                session,
                keys,
                &node,
                &handguide::clock::lockstep::DEFAULT_ORDER,
            )
            .await
            .map_err(NodeError::zenoh)?
        }
    };
    let (trigger, shutdown) = shutdown_pair();
    trigger_on_signals(trigger).map_err(|e| NodeError::Config(e.to_string()))?;
    Ok(NodeContext { clock, shutdown })
}

/// The CAN backend a node config names.
async fn open_can(
    spec: CanBackendSpec,
    session: &zenoh::Session,
    keys: &KeySpace,
    node: &NodeName,
    clock: Arc<dyn Clock>,
) -> Result<AnyCanBackend, NodeError> {
    Ok(match spec {
        CanBackendSpec::SocketCan(ifname) => {
            AnyCanBackend::SocketCan(SocketCanBackend::open(&ifname)?)
        }
        CanBackendSpec::Sim(bus) => AnyCanBackend::Sim(Box::new(
            SimZenohCanBackend::open(session, keys, bus, node.clone(), clock).await?,
        )),
        CanBackendSpec::Loopback => {
            tracing::warn!("CAN backend `loopback`: frames go nowhere, no device answers");
            AnyCanBackend::Loopback(LoopbackBackend::pair().0)
        }
        CanBackendSpec::Ideal => {
            tracing::warn!("CAN backend `ideal`: emulated wheel modules, no robot");
            AnyCanBackend::Ideal(IdealWheelsBackend::new())
        }
    })
}

fn config_err(e: impl std::fmt::Display) -> NodeError {
    NodeError::Config(e.to_string())
}

async fn arm(config_path: PathBuf, zenoh_args: ZenohArgs) -> Result<(), NodeError> {
    let config = ArmNodeConfig::load(&config_path)?;
    let session = open_session(&zenoh_args, config.zenoh.as_deref()).await?;
    let keys = KeySpace::new(&config.namespace).map_err(config_err)?;
    let node = NodeName::new(&config.node).map_err(config_err)?;
    let ctx = node_context(config.clock, &session, &keys, &config.node).await?;
    let can = open_can(
        config.can_spec()?,
        &session,
        &keys,
        &node,
        ctx.clock.clone(),
    )
    .await?;
    let exit = run_arm_node(config, session.clone(), can, ctx).await?;
    let missed = exit
        .counters
        .iter()
        .find(|(n, _)| n == "loop.missed_periods")
        .map_or(0, |(_, v)| *v);
    tracing::info!(
        ticks = exit.ticks,
        missed_periods = missed,
        "arm node exited"
    );
    session.close().await.map_err(NodeError::zenoh)?;
    Ok(())
}

async fn guide(config_path: PathBuf, zenoh_args: ZenohArgs) -> Result<(), NodeError> {
    let config = GuideNodeConfig::load(&config_path)?;
    let session = open_session(&zenoh_args, config.zenoh.as_deref()).await?;
    let keys = KeySpace::new(&config.namespace).map_err(config_err)?;
    let ctx = node_context(config.clock, &session, &keys, &config.node).await?;
    let exit = run_guide_node(config, session.clone(), ctx).await?;
    tracing::info!(
        steps = exit.steps,
        commands = exit.commands,
        "guide node exited"
    );
    session.close().await.map_err(NodeError::zenoh)?;
    Ok(())
}

async fn teleop(config_path: PathBuf, zenoh_args: ZenohArgs) -> Result<(), NodeError> {
    let config = TeleopNodeConfig::load(&config_path)?;
    let session = open_session(&zenoh_args, config.zenoh.as_deref()).await?;
    let keys = KeySpace::new(&config.namespace).map_err(config_err)?;
    let ctx = node_context(config.clock, &session, &keys, &config.node).await?;
    let source = config.evdev_source();
    let exit = run_teleop_node(config, session.clone(), source, ctx).await?;
    tracing::info!(commands = exit.commands, "teleop node exited");
    session.close().await.map_err(NodeError::zenoh)?;
    Ok(())
}

/// `handguide sim` options.
#[derive(clap::Args, Debug)]
struct SimArgs {
    /// Built-in scenario name or scenario TOML file.
    #[arg(short, long, default_value = "doorway", value_name = "NAME|FILE")]
    scenario: String,
    /// Seed override.
    #[arg(long, value_name = "N")]
    seed: Option<u64>,
    /// `guide` (forces on the arms) or `gamepad` (teleop commands); default: the scenario's.
    #[arg(long, value_name = "guide|gamepad")]
    operator: Option<String>,
    /// Write the summary as JSON to FILE.
    #[arg(long, value_name = "FILE")]
    summary: Option<PathBuf>,
    /// Record the run through the nodes to FILE.rrd (the monitor in-process; `viz` feature);
    /// open it with `rerun FILE.rrd`.
    #[arg(long, value_name = "FILE.rrd")]
    save: Option<PathBuf>,
    /// Record every message of the run (as on the wire) to an MCAP file; play it back with
    /// `handguide replay FILE.mcap`.
    #[arg(long, value_name = "FILE.mcap")]
    mcap: Option<PathBuf>,
    /// Pace to wall time instead of running lockstep as fast as possible.
    #[arg(long)]
    realtime: bool,
    /// Also listen on ENDPOINT (e.g. `tcp/127.0.0.1:7447`) so `handguide monitor -e
    /// ENDPOINT` can watch the run (repeatable; default: loopback sessions only).
    #[arg(long, value_name = "ENDPOINT")]
    listen: Vec<String>,
    /// Also run the ROS 2 bridge (deploy/nodes/ros2.toml's defaults; docs/ROS2.md): the run
    /// as ROS 2 topics the way rmw_zenoh puts them, and a ROS 2 `cmd_vel` accepted as the
    /// `nav` command source. Give a ROS 2 system a way in with `--listen`.
    #[arg(long)]
    ros2: bool,
    /// `one` Zenoh session for the simulator and every node, or a session `per-node`,
    /// linked over loopback TCP as separate processes are (slower; the same summary).
    #[arg(long, value_enum, default_value_t = handguide::embedded::Sessions::One)]
    sessions: handguide::embedded::Sessions,
    /// List the built-in scenarios, one per line, and exit.
    #[arg(long)]
    list: bool,
}

async fn embedded_sim(args: SimArgs) -> Result<Result<(), Interrupted>, NodeError> {
    if args.list {
        for name in handguide_sim::scenario::Scenario::builtin_names() {
            println!("{name}");
        }
        return Ok(Ok(()));
    }
    let scenario = match args.operator.as_deref() {
        None => args.scenario.clone(),
        Some("guide") if args.scenario == "doorway-gamepad" => "doorway".into(),
        Some("guide") => args.scenario.clone(),
        Some("gamepad") if args.scenario == "doorway" => "doorway-gamepad".into(),
        Some("gamepad") if args.scenario == "doorway-gamepad" => args.scenario.clone(),
        Some(op) => {
            return Err(NodeError::Config(format!(
                "--operator {op}: expected `guide` or `gamepad` (gamepad: with the doorway \
                 scenario; other scenarios name their operator in the file)"
            )));
        }
    };
    let opts = handguide::embedded::EmbeddedOptions {
        scenario,
        seed: args.seed,
        realtime: args.realtime,
        sessions: args.sessions,
        ..Default::default()
    };
    let (trigger, interrupt) = shutdown_pair();
    trigger_on_signals(trigger).map_err(|e| NodeError::Config(e.to_string()))?;
    let extras = handguide::embedded::EmbeddedExtras {
        save: args.save.clone(),
        mcap: args.mcap.clone(),
        listen: args.listen.clone(),
        interrupt: Some(interrupt),
        ros2: args.ros2.then(|| handguide::ros2::Ros2NodeConfig {
            accept_cmd_vel: true,
            ..Default::default()
        }),
    };
    let run = handguide::embedded::run_embedded_with(opts, &extras).await?;
    println!("{}", run.summary.to_text());
    if let Some(path) = &args.save {
        println!(
            "recording:            {} (open it with `rerun {}`)",
            path.display(),
            path.display()
        );
    }
    if let Some(path) = &args.mcap {
        println!(
            "messages:             {} (MCAP; `handguide replay {}`)",
            path.display(),
            path.display()
        );
    }
    println!(
        "wall time:            {:.2} s (real-time factor {:.2})",
        run.wall_s,
        run.real_time_factor()
    );
    if let Some(path) = args.summary {
        let json = serde_json::to_string_pretty(&run.summary)
            .map_err(|e| NodeError::Config(e.to_string()))?;
        std::fs::write(&path, json)
            .map_err(|e| NodeError::Config(format!("{}: {e}", path.display())))?;
    }
    Ok(interrupted(&run.summary))
}

/// `Err(Interrupted)` when the run was stopped from outside.
fn interrupted(s: &handguide_sim::runner::RunSummary) -> Result<(), Interrupted> {
    if s.end_reason == handguide_sim::runner::EndReason::Interrupted {
        Err(Interrupted)
    } else {
        Ok(())
    }
}

async fn sim_node(
    config_path: PathBuf,
    scenario: Option<String>,
    seed: Option<u64>,
    realtime: bool,
    summary: Option<PathBuf>,
    zenoh_args: ZenohArgs,
) -> Result<Result<(), Interrupted>, NodeError> {
    use handguide::sim_node::{Pacing, SimNodeConfig, run_sim_node};
    let mut config = SimNodeConfig::load(&config_path)?;
    if let Some(s) = scenario {
        config.scenario = s;
    }
    if seed.is_some() {
        config.seed = seed;
    }
    if realtime {
        config.pacing = Pacing::Realtime;
    }
    if summary.is_some() {
        config.summary = summary;
    }
    let scenario = config.scenario()?;
    handguide::sim_node::log_advice(&scenario);
    let params = scenario.node_params();
    let hw = config.hardware()?;
    let session = open_session(&zenoh_args, config.zenoh.as_deref()).await?;
    let (trigger, shutdown) = shutdown_pair();
    trigger_on_signals(trigger).map_err(|e| NodeError::Config(e.to_string()))?;
    let s = run_sim_node(config, session.clone(), hw, &params, shutdown).await?;
    println!("{}", s.to_text());
    session.close().await.map_err(NodeError::zenoh)?;
    Ok(interrupted(&s))
}

/// `handguide monitor` options. The Zenoh flags are the nodes' except `--connect`, which here
/// names the viewer: Zenoh endpoints are `--zenoh-connect EP` (`-e EP`).
#[cfg(feature = "viz")]
#[derive(clap::Args, Debug)]
#[command(mut_arg("connect", |a| a.long("zenoh-connect")))]
struct MonitorArgs {
    /// The robot's Zenoh namespace.
    #[arg(long, default_value = "irl1", value_name = "NS")]
    namespace: String,
    #[command(flatten)]
    sink: SinkArgs,
    /// Stop after S seconds of wall time (default: until SIGINT/SIGTERM).
    #[arg(long, value_name = "S")]
    duration_s: Option<f64>,
    /// Draw this scenario's world (walls, door, goal, guide path) and use its robot
    /// description (default: IRL-1; walls then come from the simulator's truth, if any).
    #[arg(short, long, value_name = "NAME|FILE")]
    scenario: Option<String>,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// Exactly one place for the recording.
#[cfg(feature = "viz")]
#[derive(clap::Args, Debug)]
#[group(required = true, multiple = false)]
struct SinkArgs {
    /// Start a local `rerun` viewer (from PATH) and stream to it.
    #[arg(long)]
    spawn: bool,
    /// Stream to a running viewer over gRPC, e.g. `rerun+http://HOST:9876/proxy`.
    #[arg(id = "viewer_url", long = "connect", value_name = "URL")]
    connect: Option<String>,
    /// Save to an .rrd file (complete once the monitor has stopped).
    #[arg(long, value_name = "FILE.rrd")]
    save: Option<PathBuf>,
}

#[cfg(feature = "viz")]
async fn monitor(args: MonitorArgs) -> Result<(), NodeError> {
    use handguide::monitor::{MonitorConfig, run_monitor};
    use handguide::viz::{Sink, open_sink_on, paths};
    let duration = match args.duration_s {
        None => None,
        Some(s) if s.is_finite() && s > 0.0 => Some(std::time::Duration::from_secs_f64(s)),
        Some(s) => {
            return Err(NodeError::Config(format!(
                "--duration-s {s}: expected a finite number of seconds > 0"
            )));
        }
    };
    let sink = match (args.sink.spawn, args.sink.connect, args.sink.save) {
        (true, None, None) => Sink::Spawn,
        (false, Some(url), None) => Sink::Connect(url),
        (false, None, Some(path)) => Sink::Save(path),
        _ => {
            return Err(NodeError::Config(
                "give exactly one of --spawn, --connect URL, --save FILE.rrd".into(),
            ));
        }
    };
    let mut config = MonitorConfig::new(&args.namespace);
    if let Some(name) = &args.scenario {
        let scenario =
            handguide_sim::scenario::Scenario::builtin_or_file(name).map_err(config_err)?;
        config.robot = scenario.robot;
        config.world = scenario.world;
    }
    let session = open_session(&args.zenoh, None).await?;
    let rec = open_sink_on(
        &sink,
        &format!("monitor {}", args.namespace),
        paths::LOG_TIME,
    )
    .map_err(config_err)?;
    tracing::info!(namespace = %args.namespace, %sink, "monitor starting");
    let (trigger, shutdown) = shutdown_pair();
    trigger_on_signals(trigger).map_err(|e| NodeError::Config(e.to_string()))?;
    let stats = run_monitor(&session, config, rec, shutdown, duration).await?;
    println!(
        "monitor: {} inputs, nodes seen {:?}, undecodable {:?}",
        stats.inputs, stats.nodes_seen, stats.undecodable
    );
    session.close().await.map_err(NodeError::zenoh)?;
    Ok(())
}

//! `handguide`: the node programs and tools.
//!
//! ```text
//! handguide node base --config deploy/nodes/base.toml [--zenoh-config F] [--mode peer]
//!                     [--connect EP]... [--listen EP]... [--no-multicast-scouting]
//! handguide node arm    --config deploy/nodes/arm.toml    [zenoh flags]
//! handguide node guide  --config deploy/nodes/guide.toml  [zenoh flags]
//! handguide node teleop --config deploy/nodes/teleop.toml [zenoh flags]
//! handguide node sim ...                    (later)
//! handguide sim ...                         (later: everything embedded on loopback)
//! handguide monitor ...                     (later: zenoh → rerun)
//! ```

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use clap::{Parser, Subcommand};
use handguide::arm::{ArmNodeConfig, run_arm_node};
use handguide::base::{BaseNodeConfig, ClockKind, run_base_node};
use handguide::can_backend::{
    AnyCanBackend, CanBackendSpec, LoopbackBackend, SimZenohCanBackend, SocketCanBackend,
};
use handguide::clock::{Clock, SimClockFollower, WallClock};
use handguide::guide::{GuideNodeConfig, run_guide_node};
use handguide::io::{Counters, decode_counted};
use handguide::runtime::{NodeContext, NodeError, shutdown_pair, trigger_on_signals};
use handguide::teleop::{TeleopNodeConfig, run_teleop_node};
use handguide::zenoh_config::ZenohArgs;
use handguide_protocol::NodeName;
use handguide_protocol::keys::KeySpace;

mod tool;
use handguide_protocol::msg::SimClock;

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
    /// Run everything embedded in one process on loopback (not yet implemented).
    Sim,
    /// Stream Zenoh traffic to a rerun viewer (not yet implemented).
    Monitor,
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
    /// The simulator as a node (not yet implemented).
    Sim,
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    let cli = Cli::parse();
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            tracing::error!(error = %e, "cannot start the tokio runtime");
            return ExitCode::FAILURE;
        }
    };
    match runtime.block_on(run(cli)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!(error = %e, "exiting");
            ExitCode::FAILURE
        }
    }
}

async fn run(cli: Cli) -> Result<(), NodeError> {
    match cli.command {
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
        Command::Tool { tool } => tool::run(tool).await,
        other => Err(NodeError::Config(format!(
            "{other:?} is not implemented yet (see docs/NODES.md)"
        ))),
    }
}

async fn base(config_path: PathBuf, zenoh_args: ZenohArgs) -> Result<(), NodeError> {
    let config = BaseNodeConfig::load(&config_path).map_err(config_err)?;
    let session = open_session(&zenoh_args, config.zenoh.as_deref()).await?;
    let keys = KeySpace::new(&config.namespace).map_err(config_err)?;
    let node = NodeName::new(&config.node).map_err(config_err)?;
    let ctx = node_context(config.clock, &session, &keys).await?;
    let spec = config.can_spec().map_err(config_err)?;
    let can = open_can(spec, &session, &keys, &node, ctx.clock.clone()).await?;
    let exit = run_base_node(config, session.clone(), can, ctx).await?;
    tracing::info!(steps = exit.steps, "base node exited");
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
) -> Result<NodeContext, NodeError> {
    let clock: Arc<dyn Clock> = match kind {
        ClockKind::Wall => Arc::new(WallClock::new()),
        ClockKind::Sim => Arc::new(follow_sim_clock(session, keys).await?),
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
            tracing::warn!("CAN backend `loopback`: frames go nowhere");
            AnyCanBackend::Loopback(LoopbackBackend::pair().0)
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
    let ctx = node_context(config.clock, &session, &keys).await?;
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
    let ctx = node_context(config.clock, &session, &keys).await?;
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
    let ctx = node_context(config.clock, &session, &keys).await?;
    let source = config.evdev_source();
    let exit = run_teleop_node(config, session.clone(), source, ctx).await?;
    tracing::info!(commands = exit.commands, "teleop node exited");
    session.close().await.map_err(NodeError::zenoh)?;
    Ok(())
}

/// A clock that follows `<ns>/sim/clock`, fed by a background task.
async fn follow_sim_clock(
    session: &zenoh::Session,
    keys: &KeySpace,
) -> Result<SimClockFollower, NodeError> {
    let follower = SimClockFollower::new();
    let sub = session
        .declare_subscriber(keys.sim_clock())
        .await
        .map_err(NodeError::zenoh)?;
    let f = follower.clone();
    tokio::spawn(async move {
        let mut counters = Counters::default();
        while let Ok(sample) = sub.recv_async().await {
            if let Some(msg) =
                decode_counted::<SimClock>(&sample.payload().to_bytes(), &mut counters)
            {
                f.observe(&msg);
            }
        }
    });
    Ok(follower)
}

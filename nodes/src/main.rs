//! `handguide`: the node programs and tools.
//!
//! ```text
//! handguide node base --config deploy/nodes/base.toml [--zenoh-config F] [--mode peer]
//!                     [--connect EP]... [--listen EP]... [--no-multicast-scouting]
//! handguide node arm|guide|teleop|sim ...   (later)
//! handguide sim ...                         (later: everything embedded on loopback)
//! handguide monitor ...                     (later: zenoh → rerun)
//! ```

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use clap::{Parser, Subcommand};
use handguide::base::{BaseNodeConfig, ClockKind, run_base_node};
use handguide::can_backend::{
    AnyCanBackend, CanBackendSpec, LoopbackBackend, SimZenohCanBackend, SocketCanBackend,
};
use handguide::clock::{Clock, SimClockFollower, WallClock};
use handguide::io::{Counters, decode_counted};
use handguide::runtime::{NodeContext, NodeError, shutdown_pair, trigger_on_signals};
use handguide::zenoh_config::ZenohArgs;
use handguide_protocol::NodeName;
use handguide_protocol::keys::KeySpace;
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
    /// The arm node (not yet implemented).
    Arm,
    /// The guide node (not yet implemented).
    Guide,
    /// The teleop node (not yet implemented).
    Teleop,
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
        other => Err(NodeError::Config(format!(
            "{other:?} is not implemented yet (see docs/NODES.md)"
        ))),
    }
}

async fn base(config_path: PathBuf, zenoh_args: ZenohArgs) -> Result<(), NodeError> {
    let config =
        BaseNodeConfig::load(&config_path).map_err(|e| NodeError::Config(e.to_string()))?;
    let zconfig = zenoh_args
        .to_config(config.zenoh.as_deref())
        .map_err(|e| NodeError::Config(e.to_string()))?;
    let session = zenoh::open(zconfig).await.map_err(NodeError::zenoh)?;
    let keys = KeySpace::new(&config.namespace).map_err(|e| NodeError::Config(e.to_string()))?;
    let node = NodeName::new(&config.node).map_err(|e| NodeError::Config(e.to_string()))?;

    let clock: Arc<dyn Clock> = match config.clock {
        ClockKind::Wall => Arc::new(WallClock::new()),
        ClockKind::Sim => Arc::new(follow_sim_clock(&session, &keys).await?),
    };
    let (trigger, shutdown) = shutdown_pair();
    trigger_on_signals(trigger).map_err(|e| NodeError::Config(e.to_string()))?;
    let ctx = NodeContext {
        clock: clock.clone(),
        shutdown,
    };
    let spec = config
        .can_spec()
        .map_err(|e| NodeError::Config(e.to_string()))?;
    let can = match spec {
        CanBackendSpec::SocketCan(ifname) => {
            AnyCanBackend::SocketCan(SocketCanBackend::open(&ifname)?)
        }
        CanBackendSpec::Sim(bus) => AnyCanBackend::Sim(Box::new(
            SimZenohCanBackend::open(&session, &keys, bus, node.clone(), clock).await?,
        )),
        CanBackendSpec::Loopback => {
            tracing::warn!("CAN backend `loopback`: wheel commands go nowhere");
            AnyCanBackend::Loopback(LoopbackBackend::pair().0)
        }
    };
    let exit = run_base_node(config, session.clone(), can, ctx).await?;
    tracing::info!(steps = exit.steps, "base node exited");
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

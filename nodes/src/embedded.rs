//! `handguide sim`: the simulator and the arm, guide and base nodes in one process, each
//! with its own Zenoh session on loopback (peer, 127.0.0.1 only, multicast scouting off),
//! talking exactly as separate processes would (CAN through the tunnel, the simulator's
//! clock, lockstep by default).

use std::sync::Arc;
use std::time::Instant;

use handguide_protocol::NodeName;
use handguide_protocol::keys::KeySpace;
use handguide_sim::runner::RunSummary;

use crate::arm::{ArmNodeConfig, run_arm_node};
use crate::base::{BaseNodeConfig, ClockKind, run_base_node};
use crate::can_backend::SimZenohCanBackend;
use crate::clock::Clock;
use crate::guide::{GuideNodeConfig, run_guide_node};
use crate::runtime::{NodeContext, NodeError, shutdown_pair};
use crate::sim_node::lockstep::{DEFAULT_ORDER, LockstepClock};
use crate::sim_node::{Pacing, SimNodeConfig, run_sim_node};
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
}

impl Default for EmbeddedOptions {
    fn default() -> Self {
        EmbeddedOptions {
            scenario: "doorway".into(),
            seed: None,
            realtime: false,
            namespace: "irl1".into(),
        }
    }
}

/// The outcome of an embedded run.
#[derive(Debug, Clone)]
pub struct EmbeddedRun {
    /// The simulator's summary.
    pub summary: RunSummary,
    /// Wall time of the run (sessions up to summary), s.
    pub wall_s: f64,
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

/// Runs the scenario to its end with every node on loopback Zenoh.
pub async fn run_embedded(opts: EmbeddedOptions) -> Result<EmbeddedRun, NodeError> {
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
    let hw = sim_config.hardware()?;
    let keys = KeySpace::new(&opts.namespace).map_err(cfg)?;

    // Full mesh on loopback: every session listens on its own port and connects to all
    // earlier ones.
    let names = ["sim", "arm", "guide", "base"];
    let mut ports = Vec::new();
    let mut sessions = Vec::new();
    for _ in names {
        let port = free_loopback_port().map_err(cfg)?;
        let config = loopback_config(Some(port), &ports).map_err(cfg)?;
        sessions.push(zenoh::open(config).await.map_err(NodeError::zenoh)?);
        ports.push(port);
    }
    let start = Instant::now();
    let (trigger, shutdown) = shutdown_pair();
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
    let guide_config = GuideNodeConfig {
        namespace: opts.namespace.clone(),
        clock: ClockKind::Sim,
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
        &sessions[3],
        &keys,
        bus("base")?,
        NodeName::new("base").map_err(cfg)?,
        clocks[2].clone(),
    )
    .await?;

    let arm = tokio::spawn(run_arm_node(
        arm_config,
        sessions[1].clone(),
        arm_can,
        ctx(0),
    ));
    let guide = tokio::spawn(run_guide_node(guide_config, sessions[2].clone(), ctx(1)));
    let base = tokio::spawn(run_base_node(
        base_config,
        sessions[3].clone(),
        base_can,
        ctx(2),
    ));
    let summary = run_sim_node(sim_config, sessions[0].clone(), hw, shutdown.clone()).await;
    let wall_s = start.elapsed().as_secs_f64();
    trigger.trigger();
    for (name, r) in [
        ("arm", arm.await.map(|r| r.map(|_| ()))),
        ("guide", guide.await.map(|r| r.map(|_| ()))),
        ("base", base.await.map(|r| r.map(|_| ()))),
    ] {
        match r {
            Ok(Ok(())) => {}
            Ok(Err(e)) => tracing::warn!(node = name, error = %e, "node ended with an error"),
            Err(e) => tracing::warn!(node = name, error = %e, "node task failed"),
        }
    }
    for s in sessions {
        let _ = s.close().await;
    }
    Ok(EmbeddedRun {
        summary: summary?,
        wall_s,
    })
}

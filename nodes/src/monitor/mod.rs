//! `handguide monitor`: subscribes to a robot's Zenoh namespace (real or simulated) and
//! streams what the messages carry to rerun (spawn a viewer, stream to a remote one over
//! gRPC, or save an `.rrd`). It only listens: it publishes nothing and declares no
//! liveliness token, so it cannot change what the robot does.
//!
//! - [`route`]: the key expressions it subscribes to and the pure key → [`route::Topic`]
//!   mapping.
//! - [`core`]: the pure message → visual mapping ([`MonitorCore`]): decode with the codec's
//!   checks, derive events, call the shared [`Visualiser`](crate::viz::Visualiser)
//!   primitives (the same the built-in runner's recordings use).
//! - this module: the Zenoh shell. Subscriber callbacks forward `(key, payload)` and
//!   liveliness changes, in arrival order, over an unbounded channel to one thread that owns
//!   the [`MonitorCore`] (rerun's time cursor is per thread, so one thread keeps every row on
//!   the right time); [`RunningMonitor::stop`] drains the channel and flushes the sink.
//!
//! Entity paths, colours and the events: `docs/VISUALISATION.md`.

pub mod core;
pub mod route;

use std::sync::Arc;
use std::sync::mpsc;
use std::time::Duration;

use handguide_protocol::keys::KeySpace;
use handguide_protocol::robot::RobotDescription;
use handguide_sim::world::World;
use tokio::sync::Notify;
use zenoh::sample::SampleKind;

pub use self::core::{Input, MonitorCore, MonitorStats};
use crate::runtime::{NodeError, Shutdown};
use crate::viz::{EventLevel, RecordingStream, Visualiser, VizConfig};

/// What the monitor shows and how.
#[derive(Debug, Clone)]
pub struct MonitorConfig {
    /// The robot's namespace (`irl1`).
    pub namespace: String,
    /// Decimation and arrow scales (scene rows per stream at most
    /// [`VizConfig::snapshot_rate_hz`] of the monitor's time base).
    pub viz: VizConfig,
    /// The robot drawn (arm kinematics, wheel geometry, footprint).
    pub robot: RobotDescription,
    /// A world to draw static (walls, door, regions, paths); without walls, the walls come
    /// from the simulator's truth, if any.
    pub world: World,
    /// Rows carry `sim_time` from the start (0 until the first simulator clock): for a
    /// monitor that knows it watches a simulation (`handguide sim --save`), so nothing it
    /// logs is missing from the `sim_time` timeline. Otherwise `sim_time` starts with the
    /// first clock heard.
    pub sim_time_from_start: bool,
}

impl MonitorConfig {
    /// The IRL-1 robot in an empty world under `namespace`, default visualisation options.
    pub fn new(namespace: &str) -> Self {
        MonitorConfig {
            namespace: namespace.to_owned(),
            viz: VizConfig::default(),
            robot: RobotDescription::irl1(),
            world: World::empty("monitor"),
            sim_time_from_start: false,
        }
    }
}

enum Msg {
    Input(Input),
    Event(EventLevel, String),
    Stop,
}

/// A monitor receiving on a session; [`RunningMonitor::stop`] ends it.
pub struct RunningMonitor {
    tx: mpsc::Sender<Msg>,
    thread: std::thread::JoinHandle<MonitorStats>,
    summary: Arc<Notify>,
    subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
}

fn zerr(e: impl std::fmt::Display) -> NodeError {
    NodeError::zenoh(e)
}

/// Declares the monitor's subscribers on `session` (data keys and `<ns>/alive/*` with
/// history, so nodes already up are reported as joined) and starts the thread that logs to
/// `rec`. The world of `config` is logged static before anything else.
pub async fn start_monitor(
    session: &zenoh::Session,
    config: MonitorConfig,
    rec: RecordingStream,
) -> Result<RunningMonitor, NodeError> {
    let keys = KeySpace::new(&config.namespace).map_err(|e| NodeError::Config(e.to_string()))?;
    let viz_err = |e: crate::viz::VizError| NodeError::Config(e.to_string());
    let viz = Visualiser::new(rec, &config.robot, &config.world)
        .and_then(|v| v.with_config(config.viz.clone()))
        .map_err(viz_err)?;
    let mut core = MonitorCore::new(viz, keys.clone(), &config.robot).map_err(viz_err)?;
    if config.sim_time_from_start {
        core.assume_sim_time();
    }

    let (tx, rx) = mpsc::channel::<Msg>();
    let summary = Arc::new(Notify::new());
    let thread = {
        let summary = summary.clone();
        std::thread::Builder::new()
            .name("monitor".into())
            .spawn(move || run_core(core, rx, &summary))
            .map_err(|e| NodeError::Config(format!("monitor thread: {e}")))?
    };

    let mut subscribers = Vec::new();
    for key in route::subscriptions(&keys) {
        let tx = tx.clone();
        subscribers.push(
            session
                .declare_subscriber(key)
                .callback(move |sample| {
                    let _ = tx.send(Msg::Input(Input::Sample {
                        key: sample.key_expr().as_str().to_owned(),
                        payload: sample.payload().to_bytes().into_owned(),
                    }));
                })
                .await
                .map_err(zerr)?,
        );
    }
    let alive_tx = tx.clone();
    subscribers.push(
        session
            .liveliness()
            .declare_subscriber(keys.alive_any())
            .history(true)
            .callback(move |sample| {
                let _ = alive_tx.send(Msg::Input(Input::Liveliness {
                    key: sample.key_expr().as_str().to_owned(),
                    alive: sample.kind() == SampleKind::Put,
                }));
            })
            .await
            .map_err(zerr)?,
    );
    tracing::info!(namespace = %config.namespace, "monitor subscribed");
    Ok(RunningMonitor {
        tx,
        thread,
        summary,
        subscribers,
    })
}

fn run_core(mut core: MonitorCore, rx: mpsc::Receiver<Msg>, summary: &Notify) -> MonitorStats {
    let mut notified = false;
    for msg in rx {
        let r = match msg {
            Msg::Input(input) => core.handle(input),
            Msg::Event(level, text) => core.log_event(level, &text),
            Msg::Stop => break,
        };
        if let Err(e) = r {
            tracing::warn!(error = %e, "monitor: the sink refused data");
        }
        if !notified && core.stats().summary_seen {
            notified = true;
            summary.notify_one();
        }
    }
    if let Err(e) = core.visualiser().flush() {
        tracing::warn!(error = %e, "monitor: flush failed");
    }
    core.stats().clone()
}

impl RunningMonitor {
    /// Logs a line to the `events` log, in order with what has been received.
    pub fn log_event(&self, level: EventLevel, text: &str) {
        let _ = self.tx.send(Msg::Event(level, text.to_owned()));
    }

    /// Resolves once the simulator's run summary (`<ns>/sim/summary`) has been logged.
    pub async fn summary_logged(&self) {
        self.summary.notified().await;
    }

    /// Undeclares the subscribers, logs everything received before, flushes the sink and
    /// returns what was seen. The recording stream is dropped with the core: when it was the
    /// last handle of a file sink, the file is complete when this returns.
    pub async fn stop(self) -> Result<MonitorStats, NodeError> {
        let RunningMonitor {
            tx,
            thread,
            subscribers,
            ..
        } = self;
        for s in subscribers {
            if let Err(e) = s.undeclare().await {
                tracing::warn!(error = %e, "monitor: undeclare failed");
            }
        }
        let _ = tx.send(Msg::Stop);
        tokio::task::spawn_blocking(move || thread.join())
            .await
            .map_err(|e| NodeError::Config(format!("monitor thread: {e}")))?
            .map_err(|_| NodeError::Config("monitor thread panicked".into()))
    }
}

/// Runs the monitor until `shutdown` (SIGINT/SIGTERM in the CLI) or, with `duration`, that
/// much wall time, whichever is first; then stops it cleanly ([`RunningMonitor::stop`]).
pub async fn run_monitor(
    session: &zenoh::Session,
    config: MonitorConfig,
    rec: RecordingStream,
    mut shutdown: Shutdown,
    duration: Option<Duration>,
) -> Result<MonitorStats, NodeError> {
    let monitor = start_monitor(session, config, rec).await?;
    match duration {
        Some(d) => {
            tokio::select! {
                _ = shutdown.wait() => {}
                _ = tokio::time::sleep(d) => {}
            }
        }
        None => shutdown.wait().await,
    }
    let stats = monitor.stop().await?;
    tracing::info!(
        inputs = stats.inputs,
        undecodable = stats.undecodable.values().sum::<u64>(),
        nodes = ?stats.nodes_seen,
        "monitor stopped"
    );
    Ok(stats)
}

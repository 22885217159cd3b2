//! What every node's shell shares: the injected clock, the shutdown signal, errors.

use std::sync::Arc;

use tokio::sync::watch;

use crate::clock::Clock;

/// A node's error, fatal at start-up (running nodes count and log instead).
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// Bad configuration.
    #[error("configuration: {0}")]
    Config(String),
    /// Zenoh failed.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// CAN failed.
    #[error(transparent)]
    Can(#[from] crate::can_backend::CanIoError),
    /// A recording could not be written or read (`handguide record` / `replay`).
    #[error("recording: {0}")]
    Recording(#[from] crate::recording::RecordingError),
}

impl NodeError {
    /// A Zenoh error.
    pub fn zenoh(e: impl std::fmt::Display) -> Self {
        NodeError::Zenoh(e.to_string())
    }
}

/// The sending side of a shutdown signal.
#[derive(Debug, Clone)]
pub struct ShutdownTrigger(Arc<watch::Sender<bool>>);

/// The receiving side: resolves once shutdown is asked for.
#[derive(Debug, Clone)]
pub struct Shutdown(watch::Receiver<bool>);

/// A connected trigger and signal.
pub fn shutdown_pair() -> (ShutdownTrigger, Shutdown) {
    let (tx, rx) = watch::channel(false);
    (ShutdownTrigger(Arc::new(tx)), Shutdown(rx))
}

impl ShutdownTrigger {
    /// Asks every holder of the matching [`Shutdown`] to stop.
    pub fn trigger(&self) {
        let _ = self.0.send(true);
    }
}

impl Shutdown {
    /// Waits until shutdown is asked for (or the trigger is dropped).
    pub async fn wait(&mut self) {
        let _ = self.0.wait_for(|v| *v).await;
    }

    /// Whether shutdown was asked for.
    pub fn is_triggered(&self) -> bool {
        *self.0.borrow()
    }
}

/// Triggers `trigger` on SIGINT or SIGTERM.
pub fn trigger_on_signals(trigger: ShutdownTrigger) -> std::io::Result<()> {
    use tokio::signal::unix::{SignalKind, signal};
    let mut term = signal(SignalKind::terminate())?;
    let mut int = signal(SignalKind::interrupt())?;
    tokio::spawn(async move {
        tokio::select! {
            _ = term.recv() => tracing::info!("SIGTERM: shutting down"),
            _ = int.recv() => tracing::info!("SIGINT: shutting down"),
        }
        trigger.trigger();
    });
    Ok(())
}

/// What a node's shell is given besides its config, session and CAN backend.
#[derive(Debug, Clone)]
pub struct NodeContext {
    /// The clock every stamp, freshness check and watchdog reads.
    pub clock: Arc<dyn Clock>,
    /// Resolves when the node should stop.
    pub shutdown: Shutdown,
}

//! rerun visualisation (feature `viz`, on by default): a sink the simulator and the nodes
//! feed, and the one place a [`RecordingStream`] is opened.
//!
//! As in rerun's own examples, the logging code never knows where its data goes: the caller
//! picks a [`Sink`] (save an `.rrd`, spawn a viewer, stream to a remote viewer over gRPC),
//! [`open_sink`] turns it into a stream, and [`Visualiser`] writes to that stream.
//!
//! ```no_run
//! use handguide::viz::{self, Sink, VizConfig};
//! use handguide_sim::scenario::Scenario;
//!
//! let scenario = Scenario::builtin("doorway")?;
//! // `handguide sim --save run.rrd`:
//! let summary = viz::record_run(&scenario, "run.rrd".as_ref(), &VizConfig::default())?;
//! // ... or any sink: `--spawn`, `--connect rerun+http://host:9876/proxy`.
//! let rec = viz::open_sink(&Sink::Spawn, "doorway seed 1")?;
//! viz::run_visualised(&scenario, rec, &VizConfig::default())?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! - [`paths`]: the entity path layout (hierarchical: `world/...`, `plots/...`, `events`).
//! - [`style`]: colours and sizes (red = true applied force, blue = estimated force).
//! - [`geometry`]: the pure parts (ICR, door opening, outlines).
//! - [`layout`]: the default viewer layout (blueprint) sent with every recording.
//! - [`Visualiser`]: `log_world` (static), the drawing primitives both producers share
//!   (`log_base_pose`, `log_wheels`, `log_icr`, `log_arm`, `log_force`, `log_twist`,
//!   `observe_steering`, `observe_contact`, `log_scalar`, the event helpers), and
//!   `log_snapshot`, which composes them for one runner snapshot (decimated on `sim_time`).
//! - [`Decimator`]: one sample per period, for the runner's snapshots and each of the
//!   monitor's streams.
//!
//! Producers: the built-in runner ([`record_run`], [`run_visualised`]) and the monitor
//! (`crate::monitor`: `handguide monitor`, `handguide sim --save`), which maps Zenoh messages
//! to the same primitives.
//!
//! The built-in runner's recordings have only the `sim_time` timeline (simulated time since
//! the start of the run; rerun's wall-clock `log_time` is turned off so a run is
//! reproducible). The monitor (`crate::monitor`, also behind `handguide sim --save`) keeps
//! `log_time` on every row and adds `sim_time` when it hears a simulator clock.
//! Layout, colours, how to open and stream: `docs/VISUALISATION.md`.

pub mod geometry;
pub mod layout;
pub mod paths;
mod record;
pub mod style;
mod visualiser;

use std::path::PathBuf;

pub use record::{record_run, recording_name, run_visualised};
pub use rerun::RecordingStream;
pub use visualiser::{
    Decimator, EventLevel, ForceKind, Visualiser, VizConfig, WheelCommand, WheelSample,
};

/// The application id of every handguide recording (the viewer groups recordings by it).
pub const APP_ID: &str = "handguide";

/// How long logged data may wait in memory before a file sink writes it (it is written sooner
/// once 2 MiB are pending, and always when the stream is dropped).
pub const FILE_FLUSH_TICK: std::time::Duration = std::time::Duration::from_secs(30);

/// Where a recording goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Sink {
    /// Write an `.rrd` file (`--save FILE.rrd`); open it later with `rerun FILE.rrd`.
    Save(PathBuf),
    /// Start the `rerun` viewer found on `PATH` (or reuse one already listening on the
    /// default port) and stream to it (`--spawn`).
    Spawn,
    /// Stream to a running viewer or server over gRPC (`--connect URL`), e.g.
    /// `rerun+http://192.168.1.20:9876/proxy`.
    Connect(String),
}

impl std::fmt::Display for Sink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Sink::Save(p) => write!(f, "save to {}", p.display()),
            Sink::Spawn => f.write_str("spawn a viewer"),
            Sink::Connect(url) => write!(f, "stream to {url}"),
        }
    }
}

/// A visualisation that could not be set up or written.
#[derive(Debug, thiserror::Error)]
pub enum VizError {
    /// rerun refused to open or write the stream.
    #[error("rerun: {0}")]
    Rerun(#[from] rerun::RecordingStreamError),
    /// The data did not reach the sink.
    #[error("rerun flush: {0}")]
    Flush(String),
    /// A bad option or robot description.
    #[error("visualisation: {0}")]
    Config(String),
    /// The simulator could not be built for the scenario.
    #[error(transparent)]
    Sim(#[from] handguide_sim::runner::RunError),
}

/// Opens a [`RecordingStream`] for `sink`, application [`APP_ID`], named `recording_name`
/// (shown in the viewer's recording list), with [`layout::default_blueprint`] as its layout
/// (made active: a viewer receiving the stream switches to it). The stream is everything a [`Visualiser`] needs; dropping its last handle flushes
/// it (and, for a file, writes the footer).
pub fn open_sink(sink: &Sink, recording_name: &str) -> Result<RecordingStream, VizError> {
    open_sink_on(sink, recording_name, paths::SIM_TIME)
}

/// Makes ring the process's rustls crypto provider, if none is set. The rerun SDK's HTTP
/// client (ehttp → ureq, used by its cloud log-in and analytics, never by handguide) is
/// built without a provider of its own: that one was aws-lc-sys, 4 % of a clean release
/// build (third_party/ehttp/PATCH.md); ring is the one our TLS links already use. Without a
/// process default, ureq would panic on its first HTTPS request.
// rustls 0.23.48 deprecates ring's provider for want of post-quantum key exchange (that needs
// aws-lc-rs, the library this removes); zenoh-link-tls uses the same one.
#[allow(deprecated)]
pub fn install_tls_provider() {
    if rustls::crypto::CryptoProvider::get_default().is_none() {
        // Err only when another thread installed one first: either way one is set.
        let _ = rustls::crypto::ring::default_provider().install_default();
    }
}

/// [`open_sink`] with the viewer's time panel on `timeline` ([`paths::SIM_TIME`] or
/// [`paths::LOG_TIME`]).
pub fn open_sink_on(
    sink: &Sink,
    recording_name: &str,
    timeline: &str,
) -> Result<RecordingStream, VizError> {
    install_tls_provider();
    let builder = rerun::RecordingStreamBuilder::new(APP_ID)
        .recording_name(recording_name)
        .with_blueprint(layout::default_blueprint_on(timeline));
    let rec = match sink {
        // Chunks by size, not by wall time: a sim runs at any speed, and rerun's 200 ms tick
        // would cut a slow (debug) run into one-row chunks, ten times the file size.
        Sink::Save(path) => builder
            .batcher_config(rerun::log::ChunkBatcherConfig {
                flush_tick: FILE_FLUSH_TICK,
                ..rerun::log::ChunkBatcherConfig::DEFAULT
            })
            .save(path)?,
        Sink::Spawn => builder.spawn()?,
        Sink::Connect(url) => builder.connect_grpc_opts(url.clone())?,
    };
    Ok(rec)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// rerun's HTTP client has no crypto provider of its own (third_party/ehttp/PATCH.md):
    /// opening a sink must leave one for the process, or its first HTTPS request panics.
    #[test]
    fn opening_a_sink_leaves_a_tls_provider_for_reruns_http_client() {
        let dir = std::env::temp_dir().join(format!("hg-viz-tls-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("tls.rrd");
        let rec = open_sink(&Sink::Save(path.clone()), "tls").unwrap();
        let provider = rustls::crypto::CryptoProvider::get_default().expect("a provider is set");
        assert!(!provider.cipher_suites.is_empty());
        // What ureq does with it: a client configuration from the process default.
        let config = rustls::ClientConfig::builder_with_provider(provider.clone())
            .with_safe_default_protocol_versions();
        assert!(config.is_ok());
        drop(rec);
        let _ = std::fs::remove_dir_all(&dir);
    }
}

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

pub use re_sdk::RecordingStream;
pub use record::{record_run, recording_name, run_visualised};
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
    Rerun(#[from] re_sdk::RecordingStreamError),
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

/// Makes ring the process's rustls crypto provider, if none is set. rerun's gRPC client
/// (tonic, which streams to a `rerun+https://` viewer) is built without a provider of its own
/// and takes the process default; ring is the one our TLS links already use.
// rustls 0.23.48 deprecates ring's provider for want of post-quantum key exchange (that needs
// aws-lc-rs, a C library of 88 s of build); zenoh-link-tls uses the same one.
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
    let builder = re_sdk::RecordingStreamBuilder::new(APP_ID)
        .recording_name(recording_name)
        .with_blueprint(layout::default_blueprint_on(timeline));
    let rec = match sink {
        // Chunks by size, not by wall time: a sim runs at any speed, and rerun's 200 ms tick
        // would cut a slow (debug) run into one-row chunks, ten times the file size.
        Sink::Save(path) => builder
            .batcher_config(re_sdk::log::ChunkBatcherConfig {
                flush_tick: FILE_FLUSH_TICK,
                ..re_sdk::log::ChunkBatcherConfig::DEFAULT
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

    /// rerun's gRPC client has no crypto provider of its own: opening a sink must leave one
    /// for the process, which a `rerun+https://` connection takes.
    #[test]
    fn opening_a_sink_leaves_a_tls_provider_for_reruns_grpc_client() {
        let dir = std::env::temp_dir().join(format!("hg-viz-tls-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("tls.rrd");
        let rec = open_sink(&Sink::Save(path.clone()), "tls").unwrap();
        let provider = rustls::crypto::CryptoProvider::get_default().expect("a provider is set");
        assert!(!provider.cipher_suites.is_empty());
        // What tonic does with it: a client configuration from the process default.
        let config = rustls::ClientConfig::builder_with_provider(provider.clone())
            .with_safe_default_protocol_versions();
        assert!(config.is_ok());
        drop(rec);
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// `--connect URL` streams over gRPC: the sink dials the viewer's address and opens
    /// an HTTP/2 connection (gRPC's transport) for the recording. A listener on loopback
    /// stands in for the viewer and reads the client's connection preface.
    #[test]
    fn a_connect_sink_dials_the_viewer_and_speaks_grpc() {
        use std::io::Read as _;
        use std::time::{Duration, Instant};
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        listener.set_nonblocking(true).unwrap();
        let port = listener.local_addr().unwrap().port();
        let url = format!("rerun+http://127.0.0.1:{port}/proxy");
        let rec = open_sink(&Sink::Connect(url), "grpc").unwrap();
        rec.log(
            "probe",
            &re_sdk_types::archetypes::Points3D::new([(0.0_f32, 0.0, 0.0)]),
        )
        .unwrap();
        let deadline = Instant::now() + Duration::from_secs(20);
        let mut conn = loop {
            match listener.accept() {
                Ok((conn, _)) => break conn,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    assert!(Instant::now() < deadline, "the sink never dialled {port}");
                    std::thread::sleep(Duration::from_millis(10));
                }
                Err(e) => panic!("accept: {e}"),
            }
        };
        conn.set_nonblocking(false).unwrap();
        conn.set_read_timeout(Some(Duration::from_secs(10)))
            .unwrap();
        let mut preface = [0_u8; 24];
        conn.read_exact(&mut preface).unwrap();
        assert_eq!(&preface, b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n");
        drop(conn);
        drop(listener);
        // Nobody answers: the stream gives up on what it holds without hanging the caller.
        rec.flush_with_timeout(Duration::from_millis(200)).ok();
        drop(rec);
    }

    /// A URL that is not a viewer's proxy endpoint is refused when the sink is opened, with
    /// rerun's reason, before anything is logged.
    #[test]
    fn a_connect_sink_refuses_a_url_that_is_not_a_proxy_endpoint() {
        for url in [
            "http://127.0.0.1:9876",
            "rerun+http://127.0.0.1:9876/catalog",
            "nonsense",
        ] {
            let err = open_sink(&Sink::Connect(url.into()), "bad").expect_err(url);
            assert!(matches!(err, VizError::Rerun(_)), "{url}: {err}");
            assert!(err.to_string().starts_with("rerun: "), "{url}: {err}");
        }
    }
}

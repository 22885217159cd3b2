//! The one place a `zenoh::Config` is built: a JSON5 file from `deploy/zenoh/` plus the
//! command-line overrides every node shares (after zenoh's own examples' `CommonArgs`), and
//! a loopback configuration for embedded runs and tests.

use std::net::TcpListener;
use std::path::PathBuf;

use serde_json::json;

/// Why a Zenoh configuration could not be built.
#[derive(Debug, thiserror::Error)]
pub enum ZenohConfigError {
    /// The file could not be read or parsed.
    #[error("zenoh config {path}: {reason}")]
    File {
        /// The file.
        path: PathBuf,
        /// Zenoh's message.
        reason: String,
    },
    /// An override was refused.
    #[error("zenoh config key `{key}` = {value}: {reason}")]
    Override {
        /// The configuration key.
        key: &'static str,
        /// The value tried.
        value: String,
        /// Zenoh's message.
        reason: String,
    },
    /// No free loopback port could be found.
    #[error("no free loopback TCP port: {0}")]
    NoPort(std::io::Error),
}

/// Zenoh session mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ZenohMode {
    /// Peer-to-peer (the default on the robot).
    Peer,
    /// Client of a router.
    Client,
    /// A router.
    Router,
}

impl ZenohMode {
    fn as_str(self) -> &'static str {
        match self {
            ZenohMode::Peer => "peer",
            ZenohMode::Client => "client",
            ZenohMode::Router => "router",
        }
    }
}

/// The Zenoh flags every node accepts (flattened into each subcommand).
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ZenohArgs {
    /// A Zenoh JSON5 configuration file (overrides the node config's `zenoh` entry).
    #[arg(id = "zenoh_config", long = "zenoh-config", value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// The Zenoh session mode.
    #[arg(long, value_enum)]
    pub mode: Option<ZenohMode>,
    /// Endpoints to connect to, e.g. `tcp/10.0.0.2:7447` (repeatable).
    #[arg(short = 'e', long = "connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Endpoints to listen on, e.g. `tcp/0.0.0.0:7447` (repeatable).
    #[arg(short = 'l', long = "listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Disable multicast scouting.
    #[arg(long)]
    pub no_multicast_scouting: bool,
}

fn set(
    config: &mut zenoh::Config,
    key: &'static str,
    value: serde_json::Value,
) -> Result<(), ZenohConfigError> {
    let text = value.to_string();
    config
        .insert_json5(key, &text)
        .map_err(|e| ZenohConfigError::Override {
            key,
            value: text,
            reason: e.to_string(),
        })
}

impl ZenohArgs {
    /// The configuration: the file given here, else `default_file` (from the node config),
    /// else Zenoh's defaults; then the flags on top.
    pub fn to_config(
        &self,
        default_file: Option<&std::path::Path>,
    ) -> Result<zenoh::Config, ZenohConfigError> {
        let file = self.config.as_deref().or(default_file);
        let mut config = match file {
            Some(path) => zenoh::Config::from_file(path).map_err(|e| ZenohConfigError::File {
                path: path.to_owned(),
                reason: e.to_string(),
            })?,
            None => zenoh::Config::default(),
        };
        if let Some(mode) = self.mode {
            set(&mut config, "mode", json!(mode.as_str()))?;
        }
        if !self.connect.is_empty() {
            set(&mut config, "connect/endpoints", json!(self.connect))?;
        }
        if !self.listen.is_empty() {
            set(&mut config, "listen/endpoints", json!(self.listen))?;
        }
        if self.no_multicast_scouting {
            set(&mut config, "scouting/multicast/enabled", json!(false))?;
        }
        Ok(config)
    }
}

/// A peer that talks only over loopback: listens on `tcp/127.0.0.1:<listen_port>` (0: none,
/// for a pure connector), connects to the given loopback ports, and has multicast scouting
/// off so nothing leaks onto the network. For embedded runs and tests.
pub fn loopback_config(
    listen_port: Option<u16>,
    connect_ports: &[u16],
) -> Result<zenoh::Config, ZenohConfigError> {
    let mut config = zenoh::Config::default();
    set(&mut config, "mode", json!("peer"))?;
    let listen: Vec<String> = listen_port
        .map(|p| format!("tcp/127.0.0.1:{p}"))
        .into_iter()
        .collect();
    set(&mut config, "listen/endpoints", json!(listen))?;
    let connect: Vec<String> = connect_ports
        .iter()
        .map(|p| format!("tcp/127.0.0.1:{p}"))
        .collect();
    set(&mut config, "connect/endpoints", json!(connect))?;
    set(&mut config, "scouting/multicast/enabled", json!(false))?;
    Ok(config)
}

/// A TCP port on 127.0.0.1 that was free a moment ago (bind to port 0, read, release). Tests
/// and embedded runs use it to give each listening session its own port.
pub fn free_loopback_port() -> Result<u16, ZenohConfigError> {
    let l = TcpListener::bind("127.0.0.1:0").map_err(ZenohConfigError::NoPort)?;
    let port = l.local_addr().map_err(ZenohConfigError::NoPort)?.port();
    Ok(port)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_override_the_file() {
        let dir = std::env::temp_dir().join(format!("hg-zcfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("z.json5");
        std::fs::write(
            &file,
            r#"{ mode: "client", connect: { endpoints: ["tcp/10.0.0.1:7447"] } }"#,
        )
        .unwrap();
        let args = ZenohArgs {
            config: None,
            mode: Some(ZenohMode::Peer),
            connect: vec!["tcp/127.0.0.1:1234".into()],
            listen: vec!["tcp/127.0.0.1:1235".into()],
            no_multicast_scouting: true,
        };
        let c = args.to_config(Some(&file)).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"peer\"");
        assert!(c.get_json("connect/endpoints").unwrap().contains("1234"));
        assert!(c.get_json("listen/endpoints").unwrap().contains("1235"));
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        // No flags: the file's values stand.
        let c = ZenohArgs::default().to_config(Some(&file)).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"client\"");
        assert!(
            ZenohArgs::default()
                .to_config(Some(&dir.join("missing.json5")))
                .is_err()
        );
    }

    #[test]
    fn deploy_files_parse() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/zenoh");
        let mut n = 0;
        for entry in std::fs::read_dir(root).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "json5") {
                zenoh::Config::from_file(&path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
                n += 1;
            }
        }
        assert!(n >= 3);
    }

    #[test]
    fn loopback_never_scouts_multicast() {
        let c = loopback_config(Some(7000), &[7001]).unwrap();
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert!(
            c.get_json("listen/endpoints")
                .unwrap()
                .contains("127.0.0.1:7000")
        );
        assert!(
            c.get_json("connect/endpoints")
                .unwrap()
                .contains("127.0.0.1:7001")
        );
        let c = loopback_config(None, &[]).unwrap();
        assert_eq!(c.get_json("listen/endpoints").unwrap(), "[]");
        assert!(free_loopback_port().unwrap() > 0);
    }
}

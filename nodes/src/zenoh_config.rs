//! The one place a `zenoh::Config` is built: a JSON5 file from `deploy/zenoh/` plus the
//! command-line overrides every node shares (after zenoh's own examples' `CommonArgs`), and
//! a loopback configuration for embedded runs and tests.
//!
//! # Certificate paths
//!
//! The secured files (`deploy/zenoh/secure/*.json5`) name their TLS files by absolute paths
//! in the installed layout (`/etc/handguide/pki/<file>`). Each path in
//! [`TLS_FILE_KEYS`] is resolved, in this order:
//!
//! 1. a PKI directory (`--pki-dir DIR`, else the `HANDGUIDE_PKI_DIR` environment variable,
//!    when set and non-empty): the file's *name* is looked up in it, whatever directory
//!    the JSON5 file says (`/etc/handguide/pki/torso.pem` → `DIR/torso.pem`);
//! 2. otherwise a relative path is taken relative to the JSON5 file's directory;
//! 3. an absolute path stands as written.
//!
//! The result must be an existing regular file; if not, the configuration is refused with
//! [`ZenohConfigError::TlsFile`], naming the key, the path tried and where it came from
//! (Zenoh's own error for a missing certificate only surfaces when a link opens, and says
//! neither).

use std::net::TcpListener;
use std::path::{Path, PathBuf};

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
    /// A TLS certificate or key named by the configuration is not a readable file.
    #[error(
        "zenoh config `{key}`: {path} is not a file ({origin}); see docs/DEPLOYMENT.md, \
         \"Certificates\""
    )]
    TlsFile {
        /// The configuration key.
        key: &'static str,
        /// The path after resolution.
        path: PathBuf,
        /// How the path was resolved.
        origin: String,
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
    /// Directory holding the TLS files (`ca.pem`, `<id>.pem`, `<id>.key`): every TLS path
    /// of the Zenoh config is looked up here by file name. Default: `$HANDGUIDE_PKI_DIR`,
    /// else the paths as written (relative ones from the config file's directory).
    #[arg(long, value_name = "DIR")]
    pub pki_dir: Option<PathBuf>,
}

/// The TLS file keys of a Zenoh config that [`resolve_tls_paths`] resolves.
pub const TLS_FILE_KEYS: [&str; 5] = [
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/connect_private_key",
    "transport/link/tls/connect_certificate",
];

/// The environment variable naming the PKI directory when `--pki-dir` is not given.
pub const PKI_DIR_ENV: &str = "HANDGUIDE_PKI_DIR";

/// Where one TLS file named `written` in a config file in `config_dir` is (see the module
/// docs), and a word on how that was decided.
pub fn resolve_tls_path(
    written: &Path,
    config_dir: Option<&Path>,
    pki_dir: Option<&Path>,
) -> (PathBuf, String) {
    if let Some(dir) = pki_dir {
        let name = written
            .file_name()
            .map_or_else(|| written.as_os_str().to_owned(), std::ffi::OsStr::to_owned);
        return (
            dir.join(name),
            format!(
                "file name of {} looked up in the PKI directory {}",
                written.display(),
                dir.display()
            ),
        );
    }
    match config_dir {
        Some(dir) if written.is_relative() => (
            dir.join(written),
            format!(
                "relative path {} taken from the config file's directory {}",
                written.display(),
                dir.display()
            ),
        ),
        _ => (written.to_owned(), "as written in the config file".into()),
    }
}

/// Resolves every TLS file path of `config` (read from a file in `config_dir`, if any)
/// against `pki_dir` (see the module docs), writes the results back and checks each is an
/// existing file. Keys that are unset are left alone.
pub fn resolve_tls_paths(
    config: &mut zenoh::Config,
    config_dir: Option<&Path>,
    pki_dir: Option<&Path>,
) -> Result<(), ZenohConfigError> {
    for key in TLS_FILE_KEYS {
        let Ok(raw) = config.get_json(key) else {
            continue;
        };
        let Ok(serde_json::Value::String(written)) = serde_json::from_str(&raw) else {
            continue;
        };
        if written.is_empty() {
            continue;
        }
        let (path, origin) = resolve_tls_path(Path::new(&written), config_dir, pki_dir);
        if !path.is_file() {
            return Err(ZenohConfigError::TlsFile { key, path, origin });
        }
        let text = path.to_string_lossy().into_owned();
        set(config, key, json!(text))?;
    }
    Ok(())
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
        let env_dir = std::env::var_os(PKI_DIR_ENV)
            .filter(|v| !v.is_empty())
            .map(PathBuf::from);
        let pki_dir = self.pki_dir.clone().or(env_dir);
        let config_dir = file.and_then(Path::parent).map(|d| {
            if d.as_os_str().is_empty() {
                Path::new(".")
            } else {
                d
            }
        });
        resolve_tls_paths(&mut config, config_dir, pki_dir.as_deref())?;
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

/// Lowest port [`free_loopback_port`] hands out.
const LOW_PORT: u32 = 10_000;

/// A TCP port on 127.0.0.1 that was free a moment ago (bound and released). Tests and
/// embedded runs use it to give each listening session its own port.
///
/// The port is chosen **below** the kernel's ephemeral range
/// (`/proc/sys/net/ipv4/ip_local_port_range`, from 32768 by default): a port from that range
/// (what binding port 0 returns) can be taken by another process's outgoing connection
/// between this call and the listener's bind — seen once in CI, a node refused to start
/// with "Address already in use". Each call in a process takes the next port of a sequence
/// that starts at a place of the process's own (spread by its pid), skipping ports in use;
/// where the ephemeral range leaves no room below it, port 0 as before.
///
/// Processes do not hand out each other's ports: on Linux each port handed out is first
/// **reserved** for the process's lifetime by binding the abstract Unix socket
/// `handguide-port-<port>` (one name per network namespace, gone when the process exits),
/// and a port another process reserved is skipped. Without it two processes whose
/// sequences met could both find a port free a moment before either bound it — seen in CI:
/// a test's session and an embedded `handguide sim` it ran beside picked the same port,
/// and the test's bind failed with "Address already in use".
pub fn free_loopback_port() -> Result<u16, ZenohConfigError> {
    use std::sync::atomic::{AtomicU32, Ordering};
    static NEXT: AtomicU32 = AtomicU32::new(0);
    let high = ephemeral_range_start().unwrap_or(32_768).min(65_536);
    if high < LOW_PORT + 1_000 {
        let l = TcpListener::bind("127.0.0.1:0").map_err(ZenohConfigError::NoPort)?;
        return Ok(l.local_addr().map_err(ZenohConfigError::NoPort)?.port());
    }
    let span = high - LOW_PORT;
    let start = std::process::id().wrapping_mul(2_654_435_761) % span;
    let mut last_err = None;
    for _ in 0..span.min(4_096) {
        let k = NEXT.fetch_add(1, Ordering::Relaxed);
        let port = (LOW_PORT + (start + k) % span) as u16;
        if !reserve_port(port) {
            continue;
        }
        match TcpListener::bind(("127.0.0.1", port)) {
            Ok(_) => return Ok(port),
            Err(e) => last_err = Some(e),
        }
    }
    Err(ZenohConfigError::NoPort(last_err.unwrap_or_else(|| {
        std::io::Error::new(std::io::ErrorKind::AddrInUse, "no free port")
    })))
}

/// Reserves `port` for this process among the processes that reserve theirs
/// ([`free_loopback_port`]): false if another process (or this one) already has.
#[cfg(target_os = "linux")]
fn reserve_port(port: u16) -> bool {
    use std::os::linux::net::SocketAddrExt;
    use std::os::unix::net::{SocketAddr, UnixListener};
    static HELD: std::sync::Mutex<Vec<UnixListener>> = std::sync::Mutex::new(Vec::new());
    let Ok(name) = SocketAddr::from_abstract_name(format!("handguide-port-{port}")) else {
        return true;
    };
    match UnixListener::bind_addr(&name) {
        Ok(l) => {
            if let Ok(mut held) = HELD.lock() {
                held.push(l);
            }
            true
        }
        Err(_) => false,
    }
}

/// No cross-process reservation off Linux: the TCP probe alone.
#[cfg(not(target_os = "linux"))]
fn reserve_port(_port: u16) -> bool {
    true
}

/// The first port of the kernel's ephemeral range, if it can be read.
fn ephemeral_range_start() -> Option<u32> {
    let text = std::fs::read_to_string("/proc/sys/net/ipv4/ip_local_port_range").ok()?;
    text.split_whitespace().next()?.parse().ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A port handed out is reserved: another process (a child: this test binary run again
    /// with only the probe below) cannot reserve it, nor can this one a second time.
    #[cfg(target_os = "linux")]
    #[test]
    fn a_port_handed_out_is_reserved_against_other_processes() {
        let p = free_loopback_port().unwrap();
        assert!(!reserve_port(p), "{p} is not reserved");
        let exe = std::env::current_exe().unwrap();
        let out = std::process::Command::new(exe)
            .args([
                "--exact",
                "zenoh_config::tests::reserve_probe",
                "--nocapture",
            ])
            .env("HG_RESERVE_PROBE_PORT", p.to_string())
            .output()
            .unwrap();
        let log = String::from_utf8_lossy(&out.stdout);
        assert!(log.contains(&format!("port {p} taken")), "{log}");
    }

    /// Run by the test above in a child process: tries to reserve the port it is given.
    #[cfg(target_os = "linux")]
    #[test]
    fn reserve_probe() {
        if let Some(p) = std::env::var("HG_RESERVE_PROBE_PORT")
            .ok()
            .and_then(|v| v.parse::<u16>().ok())
        {
            let state = if reserve_port(p) { "free" } else { "taken" };
            println!("port {p} {state}");
        }
    }

    #[test]
    fn free_ports_are_distinct_bindable_and_below_the_ephemeral_range() {
        let high = ephemeral_range_start().unwrap_or(32_768);
        let ports: Vec<u16> = (0..200).map(|_| free_loopback_port().unwrap()).collect();
        let mut unique = ports.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), ports.len(), "a port handed out twice");
        for p in &ports {
            if high >= LOW_PORT + 1_000 {
                assert!(u32::from(*p) >= LOW_PORT && u32::from(*p) < high, "{p}");
            }
        }
        // Free indeed: a listener binds the last one.
        let last = *ports.last().unwrap();
        assert!(TcpListener::bind(("127.0.0.1", last)).is_ok());
    }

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
            pki_dir: None,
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

    fn secure_file(dir: &Path, tls_dir: &str) -> PathBuf {
        let file = dir.join("secure.json5");
        std::fs::write(
            &file,
            format!(
                r#"{{ transport: {{ link: {{ tls: {{
                    root_ca_certificate: "{tls_dir}ca.pem",
                    listen_certificate: "{tls_dir}torso.pem",
                    listen_private_key: "{tls_dir}torso.key",
                    connect_certificate: "{tls_dir}torso.pem",
                    connect_private_key: "{tls_dir}torso.key" }} }} }} }}"#
            ),
        )
        .unwrap();
        file
    }

    fn tls(c: &zenoh::Config, key: &str) -> String {
        serde_json::from_str::<String>(&c.get_json(key).unwrap()).unwrap()
    }

    #[test]
    fn tls_paths_resolve_from_the_pki_dir_then_the_config_dir() {
        let dir = std::env::temp_dir().join(format!("hg-zcfg-pki-{}", std::process::id()));
        let pki = dir.join("pki");
        std::fs::create_dir_all(&pki).unwrap();
        for f in ["ca.pem", "torso.pem", "torso.key"] {
            std::fs::write(pki.join(f), "x").unwrap();
        }
        // 1. Absolute installed paths + a PKI directory: looked up by file name.
        let file = secure_file(&dir, "/etc/handguide/pki/");
        let args = ZenohArgs {
            pki_dir: Some(pki.clone()),
            ..ZenohArgs::default()
        };
        let c = args.to_config(Some(&file)).unwrap();
        for key in TLS_FILE_KEYS {
            let got = tls(&c, key);
            assert!(got.starts_with(pki.to_str().unwrap()), "{key}: {got}");
        }
        assert_eq!(
            tls(&c, "transport/link/tls/listen_private_key"),
            pki.join("torso.key").to_str().unwrap()
        );
        // 2. Relative paths, no PKI directory: from the config file's directory.
        let file = secure_file(&dir, "pki/");
        let (p, origin) = resolve_tls_path(Path::new("pki/ca.pem"), Some(&dir), None);
        assert_eq!(p, dir.join("pki/ca.pem"));
        assert!(origin.contains("relative"));
        let mut c = zenoh::Config::from_file(&file).unwrap();
        resolve_tls_paths(&mut c, Some(&dir), None).unwrap();
        assert_eq!(
            tls(&c, "transport/link/tls/root_ca_certificate"),
            dir.join("pki/ca.pem").to_str().unwrap()
        );
        // 3. Absolute, no PKI directory: as written, and a missing file is refused by name.
        let (p, _) = resolve_tls_path(Path::new("/etc/handguide/pki/ca.pem"), Some(&dir), None);
        assert_eq!(p, Path::new("/etc/handguide/pki/ca.pem"));
        std::fs::remove_file(pki.join("torso.key")).unwrap();
        let e = args
            .to_config(Some(&secure_file(&dir, "/etc/handguide/pki/")))
            .unwrap_err();
        let msg = e.to_string();
        assert!(
            matches!(&e, ZenohConfigError::TlsFile { key, path, .. }
                if *key == "transport/link/tls/listen_private_key" && path == &pki.join("torso.key")),
            "{msg}"
        );
        assert!(
            msg.contains("torso.key") && msg.contains("PKI directory"),
            "{msg}"
        );
        // No TLS keys at all: nothing to resolve, nothing refused.
        let mut plain = zenoh::Config::default();
        resolve_tls_paths(&mut plain, None, Some(&pki)).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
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

//! The integration tests' one support module (`mod support;` in each test file):
//! the real `handguide` binary started as separate node processes on loopback (free ports,
//! a namespace of the test's own, killed when dropped), summary comparison, and
//! [`rrd`]: `.rrd` recordings read back with rerun's own decoder (feature `viz`).

#![allow(dead_code, missing_docs, clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use handguide::zenoh_config::free_loopback_port;

#[cfg(feature = "viz")]
pub mod rrd;

/// The binary under test.
pub fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_handguide")
}

/// The workspace root (the nodes' configs name `deploy/...` relative to it).
pub fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// A scratch directory of its own for one test. It stays after the test (its configs,
/// logs and summaries are what a failure is read from); the ones earlier runs of the same
/// test left behind are removed here, once their process is gone.
pub fn scratch(name: &str) -> PathBuf {
    let tmp = std::env::temp_dir();
    let prefix = format!("hg-mp-{name}-");
    if let Ok(entries) = std::fs::read_dir(&tmp) {
        for e in entries.flatten() {
            let file = e.file_name();
            let Some(pid) = file.to_str().and_then(|f| f.strip_prefix(&prefix)) else {
                continue;
            };
            let gone = pid.parse::<u32>().is_ok_and(|pid| {
                pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists()
            });
            if gone {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
    let dir = tmp.join(format!("{prefix}{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A copy of `deploy/nodes/<file>` in `dir` with the namespace replaced by `ns`.
pub fn node_config(dir: &Path, file: &str, ns: &str) -> PathBuf {
    let text = std::fs::read_to_string(root().join("deploy/nodes").join(file)).unwrap();
    assert!(
        text.contains("namespace = \"irl1\""),
        "{file}: no namespace line"
    );
    let text = text.replace("namespace = \"irl1\"", &format!("namespace = \"{ns}\""));
    let path = dir.join(format!("{ns}-{file}"));
    std::fs::write(&path, text).unwrap();
    path
}

/// One node process; SIGKILLed (and reaped) when dropped.
pub struct NodeProc {
    pub name: String,
    pub child: Child,
    pub log: PathBuf,
}

impl NodeProc {
    /// Starts `handguide <args>` with stdout and stderr into `dir/<name>.log` (appended, so
    /// a restart's log follows the first run's).
    pub fn spawn(dir: &Path, name: &str, args: &[String]) -> NodeProc {
        let log = dir.join(format!("{name}.log"));
        let out = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log)
            .unwrap();
        let err = out.try_clone().unwrap();
        let child = Command::new(bin())
            .args(args)
            .current_dir(root())
            // The nodes' log filter: `HG_NODE_LOG` (e.g. `info,handguide::clock=debug`) or info.
            .env(
                "RUST_LOG",
                std::env::var("HG_NODE_LOG").unwrap_or_else(|_| "info".into()),
            )
            .stdin(Stdio::null())
            .stdout(out)
            .stderr(err)
            .spawn()
            .unwrap();
        NodeProc {
            name: name.to_owned(),
            child,
            log,
        }
    }

    /// Waits for the process to exit, at most `timeout`.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                return Some(s);
            }
            if Instant::now() > deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// SIGKILL, then reap.
    /// Sends signal `sig` (`TERM`, `INT`, ...) to the process.
    pub fn signal(&self, sig: &str) {
        let status = Command::new("kill")
            .args(["-s", sig, &self.child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success(), "kill -s {sig} {}: {status}", self.name);
    }

    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// The last `n` lines of the log.
    pub fn log_tail(&self, n: usize) -> String {
        let text = std::fs::read_to_string(&self.log).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(n)..].join("\n")
    }
}

impl Drop for NodeProc {
    fn drop(&mut self) {
        self.kill();
    }
}

/// The five processes of a simulated robot: sim, arm, teleop, guide, base, each listening on its own
/// loopback port and connected to every other one (a full mesh, as lockstep needs).
pub struct Robot {
    pub dir: PathBuf,
    pub ns: String,
    pub ports: Vec<(String, u16)>,
    pub procs: Vec<NodeProc>,
}

/// The node processes, in start order.
pub const NODES: [&str; 5] = ["sim", "arm", "teleop", "guide", "base"];

impl Robot {
    /// Ports and configs for namespace `ns`; nothing started yet.
    pub fn new(test: &str, ns: &str) -> Robot {
        let dir = scratch(test);
        // The nodes, and the test's observer session (every node connects to it too, so it
        // hears a restarted node from its first message).
        let ports = NODES
            .iter()
            .chain(&["observer"])
            .map(|n| ((*n).to_owned(), free_loopback_port().unwrap()))
            .collect();
        Robot {
            dir,
            ns: ns.to_owned(),
            ports,
            procs: Vec::new(),
        }
    }

    pub fn port(&self, node: &str) -> u16 {
        self.ports.iter().find(|(n, _)| n == node).unwrap().1
    }

    /// `--listen` its own port, `--connect` every other node's.
    fn zenoh_args(&self, node: &str) -> Vec<String> {
        let mut a = vec![
            "--listen".to_owned(),
            format!("tcp/127.0.0.1:{}", self.port(node)),
            "--no-multicast-scouting".to_owned(),
        ];
        for (n, p) in &self.ports {
            if n != node {
                a.push("--connect".into());
                a.push(format!("tcp/127.0.0.1:{p}"));
            }
        }
        a
    }

    /// Starts the sim node with `deploy/nodes/sim.toml` and `extra` arguments
    /// (`--scenario`, `--seed`, `--summary`, `--realtime`).
    pub fn start_sim(&mut self, extra: &[&str]) {
        let config = node_config(&self.dir, "sim.toml", &self.ns);
        let mut args: Vec<String> = vec!["node".into(), "sim".into(), "--config".into()];
        args.push(config.display().to_string());
        args.extend(extra.iter().map(|s| (*s).to_owned()));
        args.extend(self.zenoh_args("sim"));
        self.procs.push(NodeProc::spawn(&self.dir, "sim", &args));
    }

    /// Starts node `name` (`arm`, `teleop`, `guide`, `base`) with `deploy/nodes/<name>-sim.toml`.
    pub fn start_node(&mut self, name: &str) {
        let config = node_config(&self.dir, &format!("{name}-sim.toml"), &self.ns);
        let mut args: Vec<String> = vec!["node".into(), name.into(), "--config".into()];
        args.push(config.display().to_string());
        args.extend(self.zenoh_args(name));
        self.procs.push(NodeProc::spawn(&self.dir, name, &args));
    }

    /// Starts the sim then arm, teleop, guide and base.
    pub fn start_all(&mut self, sim_extra: &[&str]) {
        self.start_sim(sim_extra);
        for n in &NODES[1..] {
            self.start_node(n);
        }
    }

    pub fn proc(&mut self, name: &str) -> &mut NodeProc {
        self.procs
            .iter_mut()
            .rev()
            .find(|p| p.name == name)
            .unwrap()
    }

    /// SIGKILLs node `name` (the latest process of that name).
    pub fn kill(&mut self, name: &str) {
        self.proc(name).kill();
    }

    /// Every process's log tail, for failure messages.
    pub fn logs(&self) -> String {
        self.procs
            .iter()
            .map(|p| format!("--- {} ---\n{}", p.name, p.log_tail(15)))
            .collect::<Vec<_>>()
            .join("\n")
    }

    /// The test-side Zenoh session, listening on the observer port every node connects to
    /// (peers do not forward for each other, so it must be linked to each of them).
    pub async fn observer(&self) -> zenoh::Session {
        let config =
            handguide::zenoh_config::loopback_config(Some(self.port("observer")), &[]).unwrap();
        zenoh::open(config).await.unwrap()
    }
}

/// The summary JSON a run wrote.
pub fn read_summary(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap()
}

/// The fields in which two summaries differ (exact comparison, JSON numbers as written).
pub fn differences(a: &serde_json::Value, b: &serde_json::Value) -> Vec<String> {
    let (Some(a), Some(b)) = (a.as_object(), b.as_object()) else {
        return vec!["not objects".into()];
    };
    let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
    keys.sort();
    keys.dedup();
    keys.into_iter()
        .filter(|k| a.get(*k) != b.get(*k))
        .map(|k| format!("{k}: {:?} vs {:?}", a.get(k), b.get(k)))
        .collect()
}

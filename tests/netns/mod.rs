//! Shared harness of the networked tests (tests/netns_*.rs): a topology of network namespaces
//! made by `deploy/netns/topology.sh` under a prefix unique to the test, the `handguide`
//! binary run inside them (`ip netns exec`), and the JSON lines of `handguide tool watch`.
//!
//! Each test owns its namespaces (`hgt-<tag>-<pid>-{torso,base,sim,rogue,br}`), so tests run
//! in parallel; the addresses (10.77.0.x) exist only inside them. Everything is torn down by
//! `Drop`, also when the test fails.
//!
//! TLS is on everywhere: each topology gets a throwaway PKI (`deploy/pki/gen-certs.sh` into
//! its scratch directory), every process runs with `HANDGUIDE_PKI_DIR` pointing at it and the
//! deployed secured Zenoh configs (`deploy/zenoh/secure/*.json5`) unedited; the hosts resolve
//! `base.local` etc. through the per-namespace hosts files `topology.sh` writes. When not root or `ip netns` does not work, a test is
//! skipped with a message, or fails if the `CI` environment variable is set.

#![allow(dead_code, clippy::unwrap_used)]

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use serde_json::Value;

pub const MS: u64 = 1_000_000;
pub const BASE_ADDR: &str = "10.77.0.1";
pub const BASE_EP: &str = "tcp/10.77.0.1:7447";
/// The secured configs of the roles (relative to the repository root).
pub const SECURE_BASE: &str = "deploy/zenoh/secure/base.json5";
pub const SECURE_TORSO: &str = "deploy/zenoh/secure/torso.json5";
pub const SECURE_MONITOR: &str = "deploy/zenoh/secure/monitor.json5";
pub const SECURE_TELEOP: &str = "deploy/zenoh/secure/teleop.json5";
pub const SECURE_SIM: &str = "deploy/zenoh/secure/sim.json5";

/// Unix time, ns (the clock the nodes' stamps and the watcher's `t_ns` share).
pub fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

fn manifest_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn script() -> PathBuf {
    manifest_dir().join("deploy/netns/topology.sh")
}

/// Why network namespaces cannot be used here, if they cannot.
fn unavailable() -> Option<String> {
    let uid = Command::new("id").arg("-u").output().ok()?;
    if String::from_utf8_lossy(&uid.stdout).trim() != "0" {
        return Some("not root (network namespaces need CAP_NET_ADMIN)".into());
    }
    match Command::new("ip").args(["netns", "list"]).output() {
        Ok(o) if o.status.success() => None,
        Ok(o) => Some(format!(
            "`ip netns list` failed: {}",
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Err(e) => Some(format!("iproute2 `ip` not runnable: {e}")),
    }
}

/// Removes namespaces left by earlier runs of this suite whose process is gone.
fn reap_leftovers() {
    let Ok(o) = Command::new("ip").args(["netns", "list"]).output() else {
        return;
    };
    for name in String::from_utf8_lossy(&o.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .filter(|n| n.starts_with("hgt-"))
    {
        let pid = name.split('-').nth(2).and_then(|p| p.parse::<u32>().ok());
        if pid
            .is_some_and(|p| p != std::process::id() && !Path::new(&format!("/proc/{p}")).exists())
        {
            let _ = Command::new("ip").args(["netns", "del", name]).status();
        }
    }
}

/// One topology: host namespaces joined through a bridge namespace.
pub struct Net {
    prefix: String,
    dir: PathBuf,
}

impl Net {
    /// Brings up a topology for the test `tag` (short, [a-z0-9]); `None` = skip the test.
    pub fn up(tag: &str) -> Option<Net> {
        if let Some(why) = unavailable() {
            if std::env::var_os("CI").is_some() {
                panic!("networked test `{tag}` cannot run in CI: {why}");
            }
            eprintln!("SKIPPED networked test `{tag}`: {why} (set CI=1 to make this a failure)");
            return None;
        }
        reap_leftovers();
        let prefix = format!("hgt-{tag}-{}-", std::process::id());
        let dir = std::env::temp_dir().join(prefix.trim_end_matches('-'));
        std::fs::create_dir_all(&dir).unwrap();
        let net = Net { prefix, dir };
        let out = net.script_cmd(&["up"]).output().unwrap();
        assert!(
            out.status.success(),
            "topology.sh up: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let out = Command::new(manifest_dir().join("deploy/pki/gen-certs.sh"))
            .arg(net.pki())
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "gen-certs.sh: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        Some(net)
    }

    fn script_cmd(&self, args: &[&str]) -> Command {
        let mut c = Command::new(script());
        c.args(args).env("HG_NETNS_PREFIX", &self.prefix);
        c
    }

    /// The namespace of `host`.
    pub fn ns(&self, host: &str) -> String {
        format!("{}{host}", self.prefix)
    }

    /// A scratch directory of this test.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// This topology's throwaway PKI (`ca.pem`, `<id>.pem/.key`, `rogue/`).
    pub fn pki(&self) -> PathBuf {
        self.dir.join("pki")
    }

    /// Takes `host`'s link down (inside its namespace).
    pub fn cut(&self, host: &str) {
        assert!(self.script_cmd(&["cut", host]).status().unwrap().success());
    }

    /// Brings `host`'s link back up.
    pub fn restore(&self, host: &str) {
        assert!(
            self.script_cmd(&["restore", host])
                .status()
                .unwrap()
                .success()
        );
    }

    /// Runs `handguide ARGS...` in `host`'s namespace (with `HANDGUIDE_PKI_DIR` = this
    /// topology's PKI); JSON stdout lines are collected, stderr goes to `<name>.stderr`.
    pub fn spawn(&self, host: &str, name: &str, args: &[&str]) -> Proc {
        self.spawn_with_pki(host, name, args, &self.pki())
    }

    /// [`spawn`](Self::spawn) with another PKI directory (a rogue's).
    pub fn spawn_with_pki(&self, host: &str, name: &str, args: &[&str], pki: &Path) -> Proc {
        let log = std::fs::File::create(self.dir.join(format!("{name}.stderr"))).unwrap();
        // `nice -n -10`: the nodes stand for real-time processes; on a loaded test machine
        // they go ahead of the compiler (nice execs, so the child's pid is the node's).
        let mut child = Command::new("ip")
            .args(["netns", "exec", &self.ns(host), "nice", "-n", "-10"])
            .arg(env!("CARGO_BIN_EXE_handguide"))
            .args(args)
            .current_dir(manifest_dir())
            // `HG_NETNS_RUST_LOG` (e.g. `warn,zenoh_transport=debug`) to debug a run.
            .env(
                "RUST_LOG",
                std::env::var("HG_NETNS_RUST_LOG").unwrap_or_else(|_| "warn".into()),
            )
            .env("HANDGUIDE_PKI_DIR", pki)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(log)
            .spawn()
            .unwrap();
        let lines = Arc::new(Mutex::new(Vec::new()));
        let out = child.stdout.take().unwrap();
        let l = lines.clone();
        // The nodes log (tracing) on stdout: everything that is not a JSON line goes to
        // `<name>.log`.
        let mut log_file = std::fs::File::create(self.dir.join(format!("{name}.log"))).unwrap();
        std::thread::spawn(move || {
            use std::io::Write;
            for line in std::io::BufReader::new(out).lines() {
                let Ok(line) = line else { break };
                if line.starts_with('{')
                    && let Ok(v) = serde_json::from_str::<Value>(&line)
                {
                    l.lock().unwrap().push(v);
                } else {
                    let _ = writeln!(log_file, "{line}");
                }
            }
        });
        Proc {
            name: name.to_owned(),
            child,
            lines,
        }
    }

    /// Writes a base node config (wall clock, ideal wheel modules on an in-process bus,
    /// diagnostics every 100 ms, the deployed watchdog settings) and returns its path.
    pub fn base_config(&self) -> PathBuf {
        let path = self.dir.join("base.toml");
        std::fs::write(
            &path,
            "namespace = \"irl1\"\nnode = \"base\"\nrobot = \"deploy/robots/irl1.toml\"\n\
             can = \"ideal\"\nzenoh = \"deploy/zenoh/secure/base.json5\"\n\
             clock = \"wall\"\nrate_hz = 100.0\nwatchdog_ms = 100\n\
             stop_ramp_ms = 50\nmax_age_ms = 100\nmax_future_ms = 20\ndiag_period_ms = 100\n",
        )
        .unwrap();
        path
    }

    /// Whether something listens on TCP `port` in `host`'s namespace.
    pub fn listening(&self, host: &str, port: u16) -> bool {
        Command::new("ip")
            .args(["netns", "exec", &self.ns(host), "ss", "-Htln"])
            .arg(format!("sport = :{port}"))
            .output()
            .is_ok_and(|o| !o.stdout.is_empty())
    }

    /// The base node on the base host (ideal wheel modules on an in-process bus, the secured
    /// base config: TLS on 7447, deny-by-default ACL), and the watcher on the monitor host (a TLS client
    /// of the base with the CN=monitor certificate) once the base listens and publishes.
    pub fn base_and_watcher(&self) -> (Proc, Proc) {
        let cfg = self.base_config();
        let base = self.spawn(
            "base",
            "base",
            &["node", "base", "--config", cfg.to_str().unwrap()],
        );
        wait_until("the base listening", Duration::from_secs(20), || {
            self.listening("base", 7447)
        });
        let watch = self.watcher("monitor", "watch", "base");
        (base, watch)
    }

    /// `handguide tool watch` of node `node`'s diagnostics on `host` with the monitor's
    /// secured config; waits for base states and diagnostics.
    pub fn watcher(&self, host: &str, name: &str, node: &str) -> Proc {
        let watch = self.spawn(
            host,
            name,
            &[
                "tool",
                "watch",
                "--zenoh-config",
                SECURE_MONITOR,
                "--node",
                node,
            ],
        );
        wait_until("base state at the watcher", Duration::from_secs(20), || {
            !states(&watch).is_empty() && latest_diag(&watch).is_some()
        });
        watch
    }

    /// A commander on the torso host (the torso's secured config: a TLS peer of the base
    /// with the CN=torso certificate) at 50 Hz.
    pub fn commander(&self, name: &str, x_mps: f64, extra: &[&str]) -> Proc {
        let x = format!("{x_mps}");
        let mut args = vec![
            "tool",
            "pub-cmd-vel",
            "--zenoh-config",
            SECURE_TORSO,
            "--rate-hz",
            "50",
            "--x-mps",
            &x,
            "--log-sends",
        ];
        args.extend_from_slice(extra);
        self.spawn("torso", name, &args)
    }
}

/// The real stack on its hosts: `node base` on base, `node arm` + `node guide` on torso,
/// `node sim --realtime` on sim (the netns node configs `deploy/netns/nodes/*.toml`, which
/// name the secured Zenoh configs), and the CN=monitor watcher on monitor.
pub struct Robot {
    pub base: Proc,
    pub arm: Proc,
    pub guide: Proc,
    pub sim: Proc,
    pub watch: Proc,
}

impl Net {
    /// Starts [`Robot`] with `scenario` (a scenario file path or built-in name); returns once
    /// the watcher hears the base. The torso nodes dial the simulator as well as the base
    /// (`--connect` twice): on the robot their CAN bus is local, here it is a network link,
    /// and a link learnt only by gossip did not come back after the torso's link was cut. The sim starts last, so that the scenario's time 0 finds
    /// every node up.
    pub fn robot(&self, scenario: &str) -> Robot {
        let base = self.spawn_base("base");
        let arm = self.spawn_arm("arm");
        let guide = self.spawn_guide("guide");
        let watch = self.watcher("monitor", "watch", "base");
        let sim = self.spawn_sim(scenario);
        Robot {
            base,
            arm,
            guide,
            sim,
            watch,
        }
    }

    /// `node base` on the base host (`name`: its log files), once it listens.
    pub fn spawn_base(&self, name: &str) -> Proc {
        let base = self.spawn(
            "base",
            name,
            &["node", "base", "--config", "deploy/netns/nodes/base.toml"],
        );
        wait_until("the base listening", Duration::from_secs(20), || {
            self.listening("base", 7447)
        });
        base
    }

    /// A torso node (`arm` or `guide`) dialling the base and the simulator.
    fn spawn_torso(&self, node: &str, name: &str) -> Proc {
        let config = format!("deploy/netns/nodes/{node}.toml");
        self.spawn(
            "torso",
            name,
            &[
                "node",
                node,
                "--config",
                &config,
                "--connect",
                "tls/base.local:7447",
                "--connect",
                "tls/sim.local:7448",
            ],
        )
    }

    /// `node arm` on the torso host.
    pub fn spawn_arm(&self, name: &str) -> Proc {
        self.spawn_torso("arm", name)
    }

    /// `node guide` on the torso host.
    pub fn spawn_guide(&self, name: &str) -> Proc {
        self.spawn_torso("guide", name)
    }

    /// `node sim --realtime` on the sim host with `scenario`, its summary to `summary.json`.
    pub fn spawn_sim(&self, scenario: &str) -> Proc {
        let summary = self.dir.join("summary.json");
        self.spawn(
            "sim",
            "sim",
            &[
                "node",
                "sim",
                "--config",
                "deploy/netns/nodes/sim.toml",
                "--realtime",
                "--scenario",
                scenario,
                "--summary",
                summary.to_str().unwrap(),
            ],
        )
    }

    /// The log lines (stdout, not JSON) and stderr of `name` so far.
    pub fn log(&self, name: &str) -> String {
        let read = |ext: &str| {
            std::fs::read_to_string(self.dir.join(format!("{name}.{ext}"))).unwrap_or_default()
        };
        read("log") + &read("stderr")
    }

    /// The sim's summary JSON (after it exited).
    pub fn summary(&self) -> Option<Value> {
        let text = std::fs::read_to_string(self.dir.join("summary.json")).ok()?;
        serde_json::from_str(&text).ok()
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        let _ = self.script_cmd(&["down"]).status();
        // `HG_NETNS_KEEP_LOGS=1` keeps them after a pass too (to compare with a failure).
        if std::thread::panicking() || std::env::var_os("HG_NETNS_KEEP_LOGS").is_some() {
            // Keep the processes' logs for the post-mortem (the PKI goes).
            let _ = std::fs::remove_dir_all(self.pki());
            let why = if std::thread::panicking() {
                "netns test failed"
            } else {
                "HG_NETNS_KEEP_LOGS"
            };
            eprintln!("{why}: logs kept in {}", self.dir.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// A `handguide` process in a namespace (SIGKILLed on drop).
pub struct Proc {
    pub name: String,
    child: Child,
    lines: Arc<Mutex<Vec<Value>>>,
}

impl Proc {
    /// The JSON lines printed so far.
    pub fn lines(&self) -> Vec<Value> {
        self.lines.lock().unwrap().clone()
    }

    /// Sends `sig` (e.g. "KILL", "STOP", "CONT") to the process (`ip netns exec` execs it,
    /// so the child's pid is the node's).
    pub fn signal(&self, sig: &str) {
        let ok = Command::new("kill")
            .arg(format!("-{sig}"))
            .arg(self.child.id().to_string())
            .status()
            .unwrap()
            .success();
        assert!(ok, "kill -{sig} {}", self.name);
    }

    /// Waits for the process to exit (up to `timeout`); whether it did.
    pub fn wait_exit(&mut self, timeout: Duration) -> bool {
        let end = Instant::now() + timeout;
        while Instant::now() < end {
            if self.child.try_wait().unwrap().is_some() {
                return true;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        false
    }

    pub fn is_running(&mut self) -> bool {
        self.child.try_wait().unwrap().is_none()
    }

    /// The exit status, if it has exited.
    pub fn exit_status(&mut self) -> Option<std::process::ExitStatus> {
        self.child.try_wait().unwrap()
    }

    /// The node's pid (`ip netns exec` and `nice` exec it).
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Takes the JSON lines printed so far (a long run keeps its own, parsed, copy).
    pub fn take_lines(&self) -> Vec<Value> {
        std::mem::take(&mut *self.lines.lock().unwrap())
    }

    /// Resident memory now, KiB (`VmRSS`), if the process is there.
    pub fn rss_kib(&self) -> Option<u64> {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.pid())).ok()?;
        status
            .lines()
            .find_map(|l| l.strip_prefix("VmRSS:"))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

pub fn wait_until(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let end = Instant::now() + timeout;
    while !f() {
        assert!(Instant::now() < end, "timed out after {timeout:?}: {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// A base state as the watcher heard it.
#[derive(Debug, Clone)]
pub struct State {
    pub t_ns: u64,
    pub speed: f64,
    pub mode: String,
    /// Odometry pose (base state).
    pub x_m: f64,
    pub yaw_rad: f64,
    /// The command source the base obeyed in that step (a live, fresh command).
    pub active: Option<String>,
}

/// A velocity command as the watcher (on the monitor host, relayed by the base) heard it.
#[derive(Debug, Clone, Copy)]
pub struct Cmd {
    pub t_ns: u64,
    pub stamp_ns: u64,
    pub x_mps: f64,
}

impl Cmd {
    /// Age at reception, ms (negative: stamped in the future).
    pub fn age_ms(&self) -> f64 {
        (self.t_ns as f64 - self.stamp_ns as f64) / 1e6
    }
}

fn kind<'a>(v: &'a Value, k: &str) -> Option<&'a Value> {
    (v.get("kind")?.as_str()? == k).then_some(v)
}

pub fn states(p: &Proc) -> Vec<State> {
    parse_states(&p.lines())
}

/// The base states among watcher lines.
pub fn parse_states(lines: &[Value]) -> Vec<State> {
    lines
        .iter()
        .filter_map(|v| kind(v, "state"))
        .map(|v| State {
            t_ns: v["t_ns"].as_u64().unwrap(),
            speed: v["speed_cmd_max"].as_f64().unwrap(),
            mode: v["mode"].as_str().unwrap_or("").to_owned(),
            x_m: v["x_m"].as_f64().unwrap_or(0.0),
            yaw_rad: v["yaw_rad"].as_f64().unwrap_or(0.0),
            active: v["active"].as_str().map(str::to_owned),
        })
        .collect()
}

pub fn cmds(p: &Proc) -> Vec<Cmd> {
    parse_cmds(&p.lines())
}

/// The velocity commands among watcher lines.
pub fn parse_cmds(lines: &[Value]) -> Vec<Cmd> {
    lines
        .iter()
        .filter_map(|v| kind(v, "cmd"))
        .map(|v| Cmd {
            t_ns: v["t_ns"].as_u64().unwrap(),
            stamp_ns: v["stamp_ns"].as_u64().unwrap(),
            x_mps: v["x_mps"].as_f64().unwrap(),
        })
        .collect()
}

/// The latest counters of `<ns>/diag/base`.
pub fn latest_diag(p: &Proc) -> Option<serde_json::Map<String, Value>> {
    p.lines()
        .iter()
        .rev()
        .find_map(|v| kind(v, "diag"))
        .and_then(|v| v["counters"].as_object().cloned())
}

pub fn counter(d: &serde_json::Map<String, Value>, name: &str) -> u64 {
    d.get(name).and_then(Value::as_u64).unwrap_or(0)
}

/// Whether the latest state the watcher heard commands wheel motion.
pub fn moving(watch: &Proc) -> bool {
    states(watch).last().is_some_and(|s| s.speed > 0.1)
}

/// The stop after a fault at `t_fault`: the last command the base host heard (before the
/// first zero-speed state after it), the first zero-speed state; ms between them.
#[derive(Debug, Clone, Copy)]
pub struct Stop {
    pub last_cmd_ns: u64,
    pub last_nonzero_ns: u64,
    pub first_zero_ns: u64,
}

impl Stop {
    pub fn latency_ms(&self) -> f64 {
        (self.first_zero_ns as f64 - self.last_cmd_ns as f64) / 1e6
    }
}

/// Measures the stop after a fault injected at `t_fault` (unix ns); `None` if the base has
/// not stopped.
pub fn measure_stop(watch: &Proc, t_fault: u64) -> Option<Stop> {
    let st = states(watch);
    let first_zero = st.iter().find(|s| s.t_ns > t_fault && s.speed == 0.0)?.t_ns;
    let last_cmd = cmds(watch)
        .iter()
        .filter(|c| c.t_ns < first_zero)
        .map(|c| c.t_ns)
        .max()?;
    let last_nonzero = st
        .iter()
        .filter(|s| s.t_ns < first_zero && s.speed > 0.0)
        .map(|s| s.t_ns)
        .max()
        .unwrap_or(0);
    Some(Stop {
        last_cmd_ns: last_cmd,
        last_nonzero_ns: last_nonzero,
        first_zero_ns: first_zero,
    })
}

/// Asserts the base stays stopped from `from_ns` to `to_ns` (with states heard all along).
pub fn assert_stopped_between(watch: &Proc, from_ns: u64, to_ns: u64, what: &str) {
    let st: Vec<State> = states(watch)
        .into_iter()
        .filter(|s| s.t_ns >= from_ns && s.t_ns <= to_ns)
        .collect();
    let span_ms = (to_ns - from_ns) / MS;
    assert!(
        st.len() as u64 >= span_ms / 20,
        "{what}: only {} states in {span_ms} ms",
        st.len()
    );
    let moved: Vec<&State> = st.iter().filter(|s| s.speed != 0.0).collect();
    assert!(
        moved.is_empty(),
        "{what}: the base moved: {:?}",
        &moved[..moved.len().min(5)]
    );
}

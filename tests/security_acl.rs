//! docs/DESIGN.md §9: "only the torso's identity may publish motion commands to the base; tests prove
//! an unauthorised peer is refused". Real Zenoh sessions over TLS with mutual authentication
//! on 127.0.0.1, the deployment configs of `deploy/zenoh/secure/`, certificates made at test
//! time by `deploy/pki/gen-certs.sh`.
//!
//! The base is always `deploy/zenoh/secure/base.json5` (certificate paths redirected to the
//! test PKI, listening on a free loopback port) with a subscriber on `<ns>/cmd_vel/*` that
//! counts decoded commands by key and by header source. The attackers use bare TLS configs
//! *without* access control of their own, so a zero count proves the base refused them, not
//! that their own config held them back. Every negative case runs next to a positive control
//! on the same base: an authorised torso whose commands all arrive, so "nothing received"
//! is never "nothing worked".

// Test helpers panic on any setup failure, like the tests themselves.
#![allow(clippy::unwrap_used)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use handguide::zenoh_config::free_loopback_port;
use handguide_protocol::codec;
use handguide_protocol::keys::KeySpace;
use handguide_protocol::msg::{
    BaseState, CmdSource, CmdVel, Pose2, SteeringMode, Twist2, WheelState,
};
use handguide_protocol::{Header, NodeName};
use serde_json::json;
use zenoh::Session;
use zenoh::qos::CongestionControl;

/// Commands each publisher sends; an authorised one gets every one through. (Not always:
/// when this test was written, 1 or 2 of 20 were lost in about one run in four, each time
/// with one `TX task failed: handshake not complete` in zenoh's transport log: the TLS
/// link's reader and writer raced on one rustls connection and the transport closed,
/// zenoh#2557. The vendored zenoh-link-tls fix, third_party/zenoh-link-tls/PATCH.md, ended
/// it; docs/DEPLOYMENT.md.)
const N: usize = 20;
/// Time between two commands.
const PERIOD: Duration = Duration::from_millis(10);
/// Longest wait for a connection, a subscriber match or a positive count.
const WAIT: Duration = Duration::from_secs(5);
/// Extra time given to refused traffic after the positive control has fully arrived.
const SETTLE: Duration = Duration::from_millis(300);
/// First sequence number of warm-up messages, which the counts ignore.
const WARM_UP: u64 = 1_000_000;
/// The installed certificate directory the deployment configs name.
const INSTALLED_PKI: &str = "/etc/handguide/pki/";

fn keys() -> KeySpace {
    KeySpace::new("irl1").unwrap()
}

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// The test PKI, made once per test process by the deployment script into
/// `<target>/tmp/security_acl_pki.<pid>` (older runs' directories are removed).
fn pki() -> &'static Path {
    static PKI: OnceLock<PathBuf> = OnceLock::new();
    PKI.get_or_init(|| {
        let tmp = Path::new(env!("CARGO_TARGET_TMPDIR"));
        std::fs::create_dir_all(tmp).unwrap();
        for entry in std::fs::read_dir(tmp).unwrap().flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if let Some(pid) = name.strip_prefix("security_acl_pki.")
                && !Path::new("/proc").join(pid).exists()
            {
                let _ = std::fs::remove_dir_all(entry.path());
            }
        }
        let dir = tmp.join(format!("security_acl_pki.{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let out = Command::new("bash")
            .arg(root().join("deploy/pki/gen-certs.sh"))
            .arg("--force")
            .arg(&dir)
            .env("DAYS", "2")
            .env("CA_DAYS", "2")
            .output()
            .expect("run deploy/pki/gen-certs.sh");
        assert!(
            out.status.success(),
            "gen-certs.sh failed: {}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        for f in [
            "ca.pem",
            "torso.pem",
            "torso.key",
            "base.pem",
            "base.key",
            "monitor.pem",
            "monitor.key",
            "teleop.pem",
            "teleop.key",
            "sim.pem",
            "sim.key",
            "rogue/ca.pem",
            "rogue/torso.pem",
            "rogue/torso.key",
        ] {
            assert!(dir.join(f).is_file(), "gen-certs.sh did not make {f}");
        }
        dir
    })
}

fn set(config: &mut zenoh::Config, key: &str, value: serde_json::Value) {
    config
        .insert_json5(key, &value.to_string())
        .unwrap_or_else(|e| panic!("{key} = {value}: {e}"));
}

const TLS_PATH_KEYS: [&str; 5] = [
    "root_ca_certificate",
    "listen_private_key",
    "listen_certificate",
    "connect_private_key",
    "connect_certificate",
];

/// `deploy/zenoh/secure/<role>.json5` with its certificate paths moved from the installed
/// directory to the test PKI.
fn deployed(role: &str) -> zenoh::Config {
    let path = root().join(format!("deploy/zenoh/secure/{role}.json5"));
    let mut config =
        zenoh::Config::from_file(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut moved = 0;
    for k in TLS_PATH_KEYS {
        let key = format!("transport/link/tls/{k}");
        let value: serde_json::Value = serde_json::from_str(&config.get_json(&key).unwrap())
            .unwrap_or(serde_json::Value::Null);
        if let Some(p) = value.as_str() {
            let rest = p
                .strip_prefix(INSTALLED_PKI)
                .unwrap_or_else(|| panic!("{role}.json5 {key} = {p}: not under {INSTALLED_PKI}"));
            set(&mut config, &key, json!(pki().join(rest)));
            moved += 1;
        }
    }
    assert!(
        moved >= 3,
        "{role}.json5 names only {moved} certificate files"
    );
    config
}

/// [`deployed`] for the live tests, with Zenoh's default 10 s lease instead of the deployed
/// 500 ms: this file tests authentication and access control, not liveness, and on a CI
/// machine loaded with parallel builds a keep-alive task can starve past 500 ms, closing a
/// link mid-test (seen here as 4 to 10 consecutive messages lost).
fn deployed_live(role: &str) -> zenoh::Config {
    let mut config = deployed(role);
    set(&mut config, "transport/link/tx/lease", json!(10_000));
    config
}

/// A TLS config with no access control: trusts `ca`, presents `identity` (cert, key) if
/// any, connects to `endpoint`, listens nowhere, never scouts.
fn bare(mode: &str, endpoint: &str, ca: &Path, identity: Option<(&Path, &Path)>) -> zenoh::Config {
    let mut c = zenoh::Config::default();
    set(&mut c, "mode", json!(mode));
    set(&mut c, "connect/endpoints", json!([endpoint]));
    set(&mut c, "listen/endpoints", json!([]));
    set(&mut c, "scouting/multicast/enabled", json!(false));
    set(&mut c, "transport/link/tls/root_ca_certificate", json!(ca));
    match identity {
        Some((cert, key)) => {
            set(&mut c, "transport/link/tls/enable_mtls", json!(true));
            set(
                &mut c,
                "transport/link/tls/connect_certificate",
                json!(cert),
            );
            set(&mut c, "transport/link/tls/connect_private_key", json!(key));
        }
        None => set(&mut c, "transport/link/tls/enable_mtls", json!(false)),
    }
    c
}

fn pem(id: &str) -> (PathBuf, PathBuf) {
    (
        pki().join(format!("{id}.pem")),
        pki().join(format!("{id}.key")),
    )
}

/// What the base received, by (key, header source): the header sequence numbers.
type Counts = Arc<Mutex<HashMap<(String, String), Vec<u64>>>>;

struct Base {
    session: Session,
    port: u16,
    cmds: Counts,
    /// Samples on `<ns>/base/state` that reached the base from outside (not its own).
    state_in: Arc<Mutex<usize>>,
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
}

impl Base {
    async fn start() -> Base {
        Base::start_with(|_| {}).await
    }

    /// [`Base::start`] with the deployed config changed by `edit` first.
    async fn start_with(edit: impl FnOnce(&mut zenoh::Config)) -> Base {
        if std::env::var_os("RUST_LOG").is_some() {
            let _ = tracing_subscriber::fmt()
                .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
                .try_init();
        }
        let port = free_loopback_port().unwrap();
        let mut config = deployed_live("base");
        edit(&mut config);
        set(
            &mut config,
            "listen/endpoints",
            json!([format!("tls/127.0.0.1:{port}")]),
        );
        let session = zenoh::open(config).await.expect("base session opens");
        let cmds: Counts = Arc::default();
        let c = cmds.clone();
        let cmd_sub = session
            .declare_subscriber(keys().cmd_vel_any())
            .callback(move |s| {
                let (source, seq) = match codec::decode::<CmdVel>(&s.payload().to_bytes()) {
                    Ok(cmd) => (cmd.header.source.as_str().to_owned(), cmd.header.seq),
                    Err(_) => ("<undecodable>".to_owned(), u64::MAX),
                };
                c.lock()
                    .unwrap()
                    .entry((s.key_expr().as_str().to_owned(), source))
                    .or_default()
                    .push(seq);
            })
            .await
            .unwrap();
        let state_in = Arc::new(Mutex::new(0));
        let st = state_in.clone();
        let state_sub = session
            .declare_subscriber(keys().base_state())
            .callback(move |s| {
                // The base's own states (source `base`) come back to it locally; anything
                // else on its state key came from outside.
                let own = codec::decode::<BaseState>(&s.payload().to_bytes())
                    .is_ok_and(|m| m.header.source.as_str() == "base");
                if !own {
                    *st.lock().unwrap() += 1;
                }
            })
            .await
            .unwrap();
        Base {
            session,
            port,
            cmds,
            state_in,
            _subs: vec![cmd_sub, state_sub],
        }
    }

    /// The endpoint a peer dials (by name: the certificate's SAN has `localhost`).
    fn endpoint(&self) -> String {
        format!("tls/localhost:{}", self.port)
    }

    fn count(&self, key: &str, source: &str) -> usize {
        self.cmds
            .lock()
            .unwrap()
            .get(&(key.to_owned(), source.to_owned()))
            .map_or(0, Vec::len)
    }

    /// The sequence numbers received on `key` from `source`.
    fn seqs(&self, key: &str, source: &str) -> Vec<u64> {
        self.cmds
            .lock()
            .unwrap()
            .get(&(key.to_owned(), source.to_owned()))
            .cloned()
            .unwrap_or_default()
    }

    /// Every command the base received whose header source is `source`, any key.
    fn count_source(&self, source: &str) -> usize {
        self.cmds
            .lock()
            .unwrap()
            .iter()
            .filter(|((_, s), _)| s == source)
            .map(|(_, seqs)| seqs.len())
            .sum()
    }

    async fn connected_zids(&self) -> Vec<zenoh::session::ZenohId> {
        let mut v: Vec<_> = self.session.info().peers_zid().await.collect();
        v.extend(self.session.info().routers_zid().await);
        v
    }

    /// Waits until `peer` has a transport to the base: the peer lists the base among its
    /// peers, and, for a peer-mode session, the base lists it back (a Zenoh 1.10 peer does
    /// not list its clients in `peers_zid`).
    async fn wait_link(&self, peer: &Session, peer_mode: bool) -> bool {
        let zid = peer.zid();
        let base = self.session.zid();
        wait_for(WAIT, async || {
            let theirs = peer.info().peers_zid().await.any(|z| z == base);
            let mine = !peer_mode || self.connected_zids().await.contains(&zid);
            theirs && mine
        })
        .await
    }

    /// Publishes base states from the base itself: warm-up states (sequence numbers from
    /// [`WARM_UP`]) until `ready` says every watcher has seen one (bounded), then `N`
    /// measured ones, sequence numbers `0..N`.
    async fn publish_state(&self, ready: impl Fn() -> bool) -> bool {
        let publisher = self
            .session
            .declare_publisher(keys().base_state())
            .congestion_control(CongestionControl::Block)
            .await
            .unwrap();
        let t0 = Instant::now();
        let mut seq = WARM_UP;
        while !ready() {
            if t0.elapsed() > WAIT {
                return false;
            }
            publisher.put(state("base", seq)).await.unwrap();
            seq += 1;
            tokio::time::sleep(PERIOD).await;
        }
        for seq in 0..N as u64 {
            publisher.put(state("base", seq)).await.unwrap();
            tokio::time::sleep(PERIOD).await;
        }
        true
    }
}

/// An encoded, valid base state claiming to come from node `node`.
fn state(node: &str, seq: u64) -> Vec<u8> {
    let wheel = WheelState {
        steer_rad: 0.0,
        speed_mps: 0.0,
        steer_cmd_rad: 0.0,
        speed_cmd_mps: 0.0,
    };
    codec::encode(&BaseState {
        header: Header::new(NodeName::new(node).unwrap(), seq, now_ns()),
        pose: Pose2::default(),
        twist: Twist2::default(),
        wheels: [wheel; 4].into_iter().collect(),
        mode: SteeringMode::Stopped,
        reorientation_count: 0,
        active_source: None,
        estop_latched: false,
        odometry: None,
        wheel_fault: None,
    })
    .unwrap()
}

fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

/// Waits (bounded) until `count` reaches [`N`]; returns the count.
async fn arrived(count: impl Fn() -> usize) -> usize {
    wait_for(WAIT, async || count() >= N).await;
    count()
}

async fn wait_for(timeout: Duration, mut cond: impl AsyncFnMut() -> bool) -> bool {
    let t0 = Instant::now();
    loop {
        if cond().await {
            return true;
        }
        if t0.elapsed() > timeout {
            return false;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

fn cmd(node: &str, source: CmdSource, seq: u64) -> Vec<u8> {
    codec::encode(&CmdVel {
        header: Header::new(NodeName::new(node).unwrap(), seq, now_ns()),
        source,
        x_mps: 0.2,
        y_mps: 0.0,
        yaw_radps: 0.1,
    })
    .unwrap()
}

/// Declares a publisher on `key`, waits (bounded) for it to match a subscriber, then sends
/// `N` commands from header source `node`. Returns whether it matched.
async fn send_cmds(session: &Session, key: &str, node: &str, source: CmdSource) -> bool {
    // Blocking congestion control: a count short of N must mean "refused", never "dropped
    // by a full queue on a loaded CI machine".
    let publisher = session
        .declare_publisher(key.to_owned())
        .congestion_control(CongestionControl::Block)
        .await
        .unwrap();
    let matched = wait_for(WAIT, async || {
        publisher
            .matching_status()
            .await
            .map(|m| m.matching())
            .unwrap_or(false)
    })
    .await;
    for seq in 0..N as u64 {
        publisher.put(cmd(node, source, seq)).await.unwrap();
        tokio::time::sleep(PERIOD).await;
    }
    matched
}

/// The positive control: the deployed torso config, connected to `base`, sends `N` guide
/// commands from header source `node`, and all arrive.
async fn torso_control(base: &Base, node: &str) -> Session {
    let mut config = deployed_live("torso");
    set(&mut config, "connect/endpoints", json!([base.endpoint()]));
    let torso = zenoh::open(config).await.expect("torso session opens");
    assert!(
        base.wait_link(&torso, true).await,
        "torso never linked to the base"
    );
    let guide = keys().cmd_vel(CmdSource::Guide);
    assert!(send_cmds(&torso, &guide, node, CmdSource::Guide).await);
    let got = arrived(|| base.count(&guide, node)).await;
    assert!(
        got == N,
        "control: base received {got} of {N} torso guide commands: {:?}",
        base.seqs(&guide, node)
    );
    torso
}

/// An unauthenticated attempt: a client must fail to open, and a peer (which retries in the
/// background) must never get a transport to the base nor deliver a command, while the
/// authorised torso gets all of its through. Returns (client open failed, peer transports
/// to the base, commands received from the attacker).
async fn refused(
    base: &Base,
    node: &str,
    config: impl Fn(&str) -> zenoh::Config,
) -> (bool, usize, usize) {
    let client_failed = zenoh::open(config("client")).await.is_err();
    let peer = zenoh::open(config("peer"))
        .await
        .expect("a peer opens without links");
    let guide = keys().cmd_vel(CmdSource::Guide);
    // The attacker keeps trying while the torso proves the base is up and listening.
    let attack = async {
        for seq in 0..(3 * N) as u64 {
            peer.put(guide.clone(), cmd(node, CmdSource::Guide, seq))
                .await
                .unwrap();
            tokio::time::sleep(PERIOD).await;
        }
    };
    let control = format!("guide-{node}");
    let (torso, ()) = tokio::join!(torso_control(base, &control), attack);
    tokio::time::sleep(SETTLE).await;
    let linked = base.connected_zids().await.contains(&peer.zid()) as usize;
    let got = base.count_source(node);
    println!(
        "{node}: client open failed = {client_failed}, peer transports to base = {linked}, \
         commands received = {got}/{}, torso control = {}/{N}",
        3 * N,
        base.count(&guide, &control)
    );
    peer.close().await.unwrap();
    torso.close().await.unwrap();
    (client_failed, linked, got)
}

/// (a) The torso identity's guide commands reach the base, decoded, every one; the torso
/// cannot forge the base's state.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn torso_identity_commands_reach_the_base() {
    let base = Base::start().await;
    let torso = torso_control(&base, "guide").await;
    let guide = keys().cmd_vel(CmdSource::Guide);
    // Only the base publishes its state: a torso's forgery is dropped at the base.
    let forger = torso
        .declare_publisher(keys().base_state())
        .congestion_control(CongestionControl::Block)
        .await
        .unwrap();
    for seq in 0..N as u64 {
        forger.put(state("forger", seq)).await.unwrap();
        tokio::time::sleep(PERIOD).await;
    }
    tokio::time::sleep(SETTLE).await;
    let got = base.count(&guide, "guide");
    let forged = *base.state_in.lock().unwrap();
    println!("torso: {got}/{N} guide commands received, {forged}/{N} forged base states");
    assert_eq!(got, N);
    assert_eq!(base.count_source("<undecodable>"), 0);
    assert_eq!(forged, 0);
    torso.close().await.unwrap();
    base.session.close().await.unwrap();
}

/// (b) No certificate: the TLS handshake is refused (mutual TLS), and a plaintext TCP
/// attempt at the TLS port gets nowhere either.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn peer_without_certificate_is_refused() {
    let base = Base::start().await;
    let ca = pki().join("ca.pem");
    let endpoint = base.endpoint();
    let (client_failed, linked, got) =
        refused(&base, "nocert", |mode| bare(mode, &endpoint, &ca, None)).await;
    assert!(
        client_failed,
        "a client without a certificate opened a session"
    );
    assert_eq!(linked, 0);
    assert_eq!(got, 0);

    let plain = format!("tcp/127.0.0.1:{}", base.port);
    let (client_failed, linked, got) =
        refused(&base, "plaintext", |mode| bare(mode, &plain, &ca, None)).await;
    assert!(client_failed, "a plaintext client opened a session");
    assert_eq!(linked, 0);
    assert_eq!(got, 0);
    base.session.close().await.unwrap();
}

/// (c) A "torso" certificate from another CA is refused, though its CN is the one allowed.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn rogue_ca_torso_is_refused() {
    let base = Base::start().await;
    let ca = pki().join("ca.pem");
    let (cert, key) = (pki().join("rogue/torso.pem"), pki().join("rogue/torso.key"));
    let endpoint = base.endpoint();
    let (client_failed, linked, got) = refused(&base, "rogue", |mode| {
        bare(mode, &endpoint, &ca, Some((&cert, &key)))
    })
    .await;
    assert!(client_failed, "a rogue-CA client opened a session");
    assert_eq!(linked, 0);
    assert_eq!(got, 0);
    base.session.close().await.unwrap();
}

/// (d) A valid certificate of the wrong identity (monitor): connected, its guide commands
/// and forged base states are dropped by the base's access control, while it can still
/// watch the base's state. The deployed monitor config watches as well.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn monitor_identity_may_watch_but_not_command() {
    let base = Base::start().await;
    let (cert, key) = pem("monitor");
    let bare_monitor = zenoh::open(bare(
        "client",
        &base.endpoint(),
        &pki().join("ca.pem"),
        Some((&cert, &key)),
    ))
    .await
    .expect("a monitor with a valid certificate connects");
    let mut config = deployed_live("monitor");
    set(&mut config, "connect/endpoints", json!([base.endpoint()]));
    let monitor = zenoh::open(config)
        .await
        .expect("deployed monitor connects");
    assert!(base.wait_link(&bare_monitor, false).await);
    assert!(base.wait_link(&monitor, false).await);

    // Both watch the base state: the base's own measured states (sequence numbers below
    // N), neither warm-ups nor the bare monitor's forgeries its session delivers to itself.
    let mut watched = Vec::new();
    let mut subs = Vec::new();
    for s in [&bare_monitor, &monitor] {
        let seen = Arc::new(Mutex::new((0usize, 0usize))); // (warm-up, measured)
        let seen2 = seen.clone();
        subs.push(
            s.declare_subscriber(keys().base_state())
                .callback(move |sample| {
                    if let Ok(m) = codec::decode::<BaseState>(&sample.payload().to_bytes())
                        && m.header.source.as_str() == "base"
                    {
                        let mut seen = seen2.lock().unwrap();
                        if m.header.seq >= WARM_UP {
                            seen.0 += 1;
                        } else {
                            seen.1 += 1;
                        }
                    }
                })
                .await
                .unwrap(),
        );
        watched.push(seen);
    }
    let measured = || -> Vec<usize> { watched.iter().map(|n| n.lock().unwrap().1).collect() };

    let guide = keys().cmd_vel(CmdSource::Guide);
    let (matched, states_sent) = tokio::join!(
        send_cmds(&bare_monitor, &guide, "monitor", CmdSource::Guide),
        base.publish_state(|| watched.iter().all(|n| n.lock().unwrap().0 > 0))
    );
    assert!(states_sent, "the monitors never saw a warm-up base state");
    // The deployed monitor config: it accepts no subscriber declarations, so it never even
    // learns where a put would go, and its egress rules allow no put anyway.
    for seq in 0..N as u64 {
        monitor
            .put(guide.clone(), cmd("monitor2", CmdSource::Guide, seq))
            .await
            .unwrap();
    }
    let forged = bare_monitor
        .declare_publisher(keys().base_state())
        .congestion_control(CongestionControl::Block)
        .await
        .unwrap();
    for seq in 0..N as u64 {
        forged.put(state("forger", seq)).await.unwrap();
        tokio::time::sleep(PERIOD).await;
    }
    let torso = torso_control(&base, "guide").await;
    let low = || measured().into_iter().min().unwrap_or(0);
    arrived(low).await;
    tokio::time::sleep(SETTLE).await;
    let seen = measured();
    let (got, got2, forged_in) = (
        base.count_source("monitor"),
        base.count_source("monitor2"),
        *base.state_in.lock().unwrap(),
    );
    println!(
        "monitor: publisher matched the base's subscriber = {matched}, guide commands \
         received = {got}/{N} (bare) {got2}/{N} (deployed), forged states received = \
         {forged_in}/{N}, base states seen = {}/{N} (bare) {}/{N} (deployed)",
        seen[0], seen[1]
    );
    assert!(
        matched,
        "the base's subscriber was never visible to the monitor: the test proves nothing"
    );
    assert_eq!(got, 0, "the base accepted guide commands from CN=monitor");
    assert_eq!(got2, 0);
    assert_eq!(
        forged_in, 0,
        "the base accepted a base state from CN=monitor"
    );
    assert!(
        seen.iter().all(|n| *n == N),
        "the monitors saw {seen:?} of {N} base states"
    );
    torso.close().await.unwrap();
    bare_monitor.close().await.unwrap();
    monitor.close().await.unwrap();
    base.session.close().await.unwrap();
}

/// (e) The teleop identity commands on its own source and is dropped on the guide's.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn teleop_identity_commands_teleop_only() {
    let base = Base::start().await;
    let (cert, key) = pem("teleop");
    // Without its own access control: the base alone decides.
    let bare_teleop = zenoh::open(bare(
        "client",
        &base.endpoint(),
        &pki().join("ca.pem"),
        Some((&cert, &key)),
    ))
    .await
    .expect("teleop connects");
    // And with the deployed file.
    let mut config = deployed_live("teleop");
    set(&mut config, "connect/endpoints", json!([base.endpoint()]));
    let teleop = zenoh::open(config).await.expect("deployed teleop connects");
    assert!(base.wait_link(&bare_teleop, false).await);
    assert!(base.wait_link(&teleop, false).await);

    let teleop_key = keys().cmd_vel(CmdSource::Teleop);
    let guide = keys().cmd_vel(CmdSource::Guide);
    let (m1, m2, m3, m4) = tokio::join!(
        send_cmds(&bare_teleop, &teleop_key, "teleop", CmdSource::Teleop),
        send_cmds(&bare_teleop, &guide, "teleop", CmdSource::Guide),
        send_cmds(&teleop, &teleop_key, "teleop2", CmdSource::Teleop),
        send_cmds(&teleop, &guide, "teleop2", CmdSource::Guide),
    );
    assert!(m1 && m2 && m3, "publishers matched: {m1} {m2} {m3} {m4}");
    arrived(|| {
        base.count(&teleop_key, "teleop")
            .min(base.count(&teleop_key, "teleop2"))
    })
    .await;
    tokio::time::sleep(SETTLE).await;
    let counts = [
        base.count(&teleop_key, "teleop"),
        base.count(&guide, "teleop"),
        base.count(&teleop_key, "teleop2"),
        base.count(&guide, "teleop2"),
    ];
    println!(
        "teleop: cmd_vel/teleop received {}/{N} (bare) {}/{N} (deployed); cmd_vel/guide \
         received {}/{N} (bare) {}/{N} (deployed)",
        counts[0], counts[2], counts[1], counts[3]
    );
    assert!(
        counts[0] == N && counts[2] == N,
        "teleop commands received: {:?} (bare) {:?} (deployed)",
        base.seqs(&teleop_key, "teleop"),
        base.seqs(&teleop_key, "teleop2")
    );
    assert_eq!(
        (counts[1], counts[3]),
        (0, 0),
        "CN=teleop got guide commands through"
    );
    bare_teleop.close().await.unwrap();
    teleop.close().await.unwrap();
    base.session.close().await.unwrap();
}

/// Every secured config parses, is TLS-only with mutual TLS, never scouts by multicast,
/// denies by default and detects a silent peer well under a second.
#[test]
fn secure_configs_are_tls_only_and_deny_by_default() {
    for role in ["base", "torso", "monitor", "teleop", "sim"] {
        let c = deployed(role);
        let get = |k: &str| c.get_json(k).unwrap();
        assert_eq!(get("transport/link/protocols"), r#"["tls"]"#, "{role}");
        assert_eq!(get("transport/link/tls/enable_mtls"), "true", "{role}");
        assert_eq!(
            get("transport/link/tls/verify_name_on_connect"),
            "true",
            "{role}"
        );
        assert_eq!(get("scouting/multicast/enabled"), "false", "{role}");
        assert_eq!(get("access_control/enabled"), "true", "{role}");
        assert_eq!(
            get("access_control/default_permission"),
            r#""deny""#,
            "{role}"
        );
        let lease: u64 = get("transport/link/tx/lease").parse().unwrap();
        let keep_alive: u64 = get("transport/link/tx/keep_alive").parse().unwrap();
        assert!(lease <= 500 && keep_alive >= 4, "{role}: lease {lease} ms");
        let mode: String = serde_json::from_str(&get("mode")).unwrap();
        for list in ["listen/endpoints", "connect/endpoints"] {
            // A list, or (an unset default) one list per mode.
            let value: serde_json::Value = serde_json::from_str(&get(list)).unwrap();
            let endpoints = match &value {
                serde_json::Value::Object(per_mode) => per_mode.get(&mode).cloned(),
                v => Some(v.clone()),
            };
            let endpoints: Vec<String> = endpoints
                .map(|v| serde_json::from_value(v).unwrap())
                .unwrap_or_default();
            assert!(
                endpoints.iter().all(|e| e.starts_with("tls/")),
                "{role} {list}: {endpoints:?}"
            );
            if mode == "client" && list == "listen/endpoints" {
                assert!(endpoints.is_empty(), "{role} listens: {endpoints:?}");
            }
        }
    }
}

/// (f) The ROS 2 bridge (docs/ROS2.md, "Driving") on the torso host forwards a ROS 2
/// `cmd_vel` as `<ns>/cmd_vel/nav`: the deployed base refuses it (its rules give the torso
/// identity `cmd_vel/guide` only), and a base whose torso rule also names `*/cmd_vel/nav`
/// obeys it. The torso's guide commands arrive in both, so a zero is a refusal.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_ros2_bridge_drives_the_base_only_where_access_control_allows_nav() {
    use handguide::ros2::{Ros2NodeConfig, run_ros2_node};
    use handguide::runtime::shutdown_pair;
    use handguide_protocol::ros2::msgs::{RosMessage, Twist};
    use handguide_protocol::ros2::rmw::Attachment;
    const CMD_VEL: &str = "0/cmd_vel/geometry_msgs::msg::dds_::Twist_/\
                           RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a";
    for allow_nav in [false, true] {
        let base = Base::start_with(|config| {
            if allow_nav {
                let rules: serde_json::Value =
                    serde_json::from_str(&config.get_json("access_control/rules").unwrap())
                        .unwrap();
                let mut rules = rules.as_array().unwrap().clone();
                let torso = rules
                    .iter_mut()
                    .find(|r| r["id"] == "torso_put_in")
                    .expect("the deployed base has a torso_put_in rule");
                torso["key_exprs"]
                    .as_array_mut()
                    .unwrap()
                    .push(json!("*/cmd_vel/nav"));
                set(config, "access_control/rules", json!(rules));
            }
        })
        .await;
        let torso = torso_control(&base, "guide").await;
        let (trigger, shutdown) = shutdown_pair();
        let config = Ros2NodeConfig {
            accept_cmd_vel: true,
            ..Ros2NodeConfig::default()
        };
        let bridge = tokio::spawn(run_ros2_node(config, torso.clone(), shutdown));
        // A ROS 2 publisher on the bridge's host (its session delivers to its own
        // subscribers); repeated until the bridge's subscription is up.
        let ros_pub = torso.declare_publisher(CMD_VEL).await.unwrap();
        let nav = keys().cmd_vel(CmdSource::Nav);
        let mut twist = Twist::default();
        twist.linear.x = 0.2;
        for seq in 1..=(3 * N) as i64 {
            let attachment = Attachment {
                sequence_number: seq,
                source_timestamp_ns: now_ns() as i64,
                source_gid: [1; 16],
            };
            ros_pub
                .put(twist.to_cdr())
                .attachment(attachment.encode().to_vec())
                .await
                .unwrap();
            tokio::time::sleep(PERIOD).await;
        }
        tokio::time::sleep(SETTLE).await;
        let got = base.count(&nav, "ros2");
        trigger.trigger();
        let exit = bridge.await.unwrap().unwrap();
        let forwarded = exit
            .counters
            .iter()
            .find(|(k, _)| k == "ros2.cmd_vel.accepted")
            .map_or(0, |(_, v)| *v);
        println!("allow nav = {allow_nav}: bridge forwarded {forwarded}, base received {got}");
        assert!(
            forwarded >= N as u64,
            "the bridge forwarded only {forwarded}"
        );
        if allow_nav {
            assert!(
                got >= N,
                "allowed, yet the base received {got} of {forwarded}"
            );
        } else {
            assert_eq!(
                got, 0,
                "the deployed base accepted cmd_vel/nav from CN=torso"
            );
        }
        torso.close().await.unwrap();
        base.session.close().await.unwrap();
    }
}

//! The base node over real Zenoh sessions on loopback, with the loopback CAN backend:
//! watchdog stop when the commander dies, hostile payloads, e-stop latch, restart.
//!
//! Topology: the test's commander session listens on a free loopback port; each base node
//! session connects to it. Dropping the commander session is "the process was killed".

#![allow(clippy::unwrap_used)]

use std::sync::atomic::{AtomicI64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use handguide::base::{BaseNodeConfig, run_base_node};
use handguide::can_backend::{CanEvent, LoopbackBackend, ideal_wheel_replies};
use handguide::clock::{Clock, WallClock};
use handguide::runtime::{NodeContext, ShutdownTrigger, shutdown_pair};
use handguide::zenoh_config::{free_loopback_port, loopback_config};
use handguide_protocol::can::id::split_id;
use handguide_protocol::can::{AnyFrame, WheelCommand, decode_any};
use handguide_protocol::codec;
use handguide_protocol::keys::KeySpace;
use handguide_protocol::msg::diag::names;
use handguide_protocol::msg::{
    BaseState, CmdSource, CmdVel, Diagnostics, EStop, EStopAction, OdometryStatus, WheelFaultKind,
    WheelFaultState,
};
use handguide_protocol::{Header, NodeName};
use tokio::task::JoinHandle;

const MS: u64 = 1_000_000;

#[derive(Debug, Clone, Copy)]
struct Batch {
    t_ns: u64,
    cmds: [WheelCommand; 4],
}

impl Batch {
    fn max_speed(&self) -> f64 {
        self.cmds
            .iter()
            .map(|c| c.drive_mps.abs())
            .fold(0.0, f64::max)
    }
    fn headings(&self) -> [f64; 4] {
        self.cmds.map(|c| c.steer_rad)
    }
}

struct Base {
    task: JoinHandle<()>,
    trigger: ShutdownTrigger,
    batches: Arc<Mutex<Vec<Batch>>>,
    session: zenoh::Session,
    /// CAN nodes of the wheel modules that do not answer (silent, unplugged).
    silent: Arc<Mutex<Vec<u8>>>,
}

impl Base {
    fn batches(&self) -> Vec<Batch> {
        self.batches.lock().unwrap().clone()
    }
    fn since(&self, t_ns: u64) -> Vec<Batch> {
        self.batches()
            .into_iter()
            .filter(|b| b.t_ns > t_ns)
            .collect()
    }
}

fn keys() -> KeySpace {
    KeySpace::new("hgtest").unwrap()
}

/// Starts a base node connected to the commander's port, with a loopback CAN bus whose
/// wheel command frames are logged with their arrival time.
async fn start_base(commander_port: u16, clock: Arc<WallClock>) -> Base {
    start_base_with_silent(commander_port, clock, &[]).await
}

/// [`start_base`] with the wheel modules of `silent` (CAN nodes) never answering.
async fn start_base_with_silent(commander_port: u16, clock: Arc<WallClock>, silent: &[u8]) -> Base {
    let node_clock: Arc<dyn Clock> = clock.clone();
    start_base_on(commander_port, clock, node_clock, silent).await
}

/// [`start_base_with_silent`] with the node reading `node_clock` (the frames are still
/// timed with `clock`).
async fn start_base_on(
    commander_port: u16,
    clock: Arc<WallClock>,
    node_clock: Arc<dyn Clock>,
    silent: &[u8],
) -> Base {
    let session = zenoh::open(loopback_config(None, &[commander_port]).unwrap())
        .await
        .unwrap();
    let config = BaseNodeConfig {
        namespace: keys().namespace().to_owned(),
        diag_period_ms: 100,
        ..BaseNodeConfig::default()
    };
    let (can, mut peer) = LoopbackBackend::pair();
    let (trigger, shutdown) = shutdown_pair();
    let ctx = NodeContext {
        clock: node_clock,
        shutdown,
    };
    let batches = Arc::new(Mutex::new(Vec::new()));
    let log = batches.clone();
    let c = clock.clone();
    let silent = Arc::new(Mutex::new(silent.to_vec()));
    let quiet = silent.clone();
    tokio::spawn(async move {
        let mut cur: Vec<WheelCommand> = Vec::new();
        let mut t0 = 0;
        while let Some(f) = peer.from_node.recv().await {
            // Ideal wheel modules answer, so the base hears every wheel it drives.
            for r in ideal_wheel_replies(&[f]) {
                let (_, node) = split_id(r.id());
                if !quiet.lock().unwrap().contains(&node) {
                    let _ = peer.to_node.send(CanEvent::Frame(r));
                }
            }
            if let Ok(AnyFrame::WheelCommand(node, cmd)) = decode_any(&f) {
                if node.get() == 9 {
                    cur.clear();
                    t0 = c.now_ns();
                }
                cur.push(cmd);
                if cur.len() == 4 {
                    let cmds = [cur[0], cur[1], cur[2], cur[3]];
                    log.lock().unwrap().push(Batch { t_ns: t0, cmds });
                }
            }
        }
    });
    let s = session.clone();
    let task = tokio::spawn(async move {
        run_base_node(config, s, can, ctx).await.unwrap();
    });
    Base {
        task,
        trigger,
        batches,
        session,
        silent,
    }
}

async fn commander(port: u16) -> zenoh::Session {
    zenoh::open(loopback_config(Some(port), &[]).unwrap())
        .await
        .unwrap()
}

/// Publishes guide commands at 50 Hz on `session` until `stop` is set; returns the send
/// time of the last one.
fn guide_at_50hz(
    session: zenoh::Session,
    clock: Arc<WallClock>,
    stop: Arc<std::sync::atomic::AtomicBool>,
    twist: (f64, f64),
) -> JoinHandle<u64> {
    let offset = Arc::new(AtomicI64::new(0));
    guide_at_50hz_offset(session, clock, stop, twist, offset)
}

/// [`guide_at_50hz`] from a commander whose clock is `offset` ns off the true time (set at
/// any moment: a clock step, or drift).
fn guide_at_50hz_offset(
    session: zenoh::Session,
    clock: Arc<WallClock>,
    stop: Arc<std::sync::atomic::AtomicBool>,
    twist: (f64, f64),
    offset: Arc<AtomicI64>,
) -> JoinHandle<u64> {
    tokio::spawn(async move {
        let publisher = session
            .declare_publisher(keys().cmd_vel(CmdSource::Guide))
            .await
            .unwrap();
        let mut seq = 0;
        let mut last = 0;
        let mut tick = tokio::time::interval(Duration::from_millis(20));
        while !stop.load(std::sync::atomic::Ordering::SeqCst) {
            tick.tick().await;
            let now = clock
                .now_ns()
                .saturating_add_signed(offset.load(Ordering::SeqCst));
            let cmd = CmdVel {
                header: Header::new(NodeName::new("guide").unwrap(), seq, now),
                source: CmdSource::Guide,
                x_mps: twist.0,
                y_mps: 0.0,
                yaw_radps: twist.1,
            };
            seq += 1;
            publisher.put(codec::encode(&cmd).unwrap()).await.unwrap();
            last = now;
        }
        last
    })
}

async fn wait_until(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let deadline = tokio::time::Instant::now() + timeout;
    while !f() {
        assert!(tokio::time::Instant::now() < deadline, "timed out: {what}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// Latest diagnostics of the base, via a subscriber on `session`.
async fn diag_watch(session: &zenoh::Session) -> Arc<Mutex<Option<Diagnostics>>> {
    let latest = Arc::new(Mutex::new(None));
    let l = latest.clone();
    let sub = session
        .declare_subscriber(keys().diag(&NodeName::new("base").unwrap()))
        .await
        .unwrap();
    tokio::spawn(async move {
        while let Ok(s) = sub.recv_async().await {
            if let Ok(d) = codec::decode::<Diagnostics>(&s.payload().to_bytes()) {
                *l.lock().unwrap() = Some(d);
            }
        }
    });
    latest
}

/// Every base state the base publishes, with its receive time, via a subscriber on `session`.
async fn state_watch(
    session: &zenoh::Session,
    clock: Arc<WallClock>,
) -> Arc<Mutex<Vec<(u64, BaseState)>>> {
    let all = Arc::new(Mutex::new(Vec::new()));
    let a = all.clone();
    let sub = session
        .declare_subscriber(keys().base_state())
        .await
        .unwrap();
    tokio::spawn(async move {
        while let Ok(s) = sub.recv_async().await {
            if let Ok(m) = codec::decode::<BaseState>(&s.payload().to_bytes()) {
                a.lock().unwrap().push((clock.now_ns(), m));
            }
        }
    });
    all
}

fn counter(d: &Diagnostics, name: &str) -> u64 {
    d.counters
        .iter()
        .find(|c| c.name == name)
        .map_or(0, |c| c.value)
}

fn gauge(d: &Diagnostics, name: &str) -> Option<f64> {
    d.gauges.iter().find(|g| g.name == name).map(|g| g.value)
}

fn moving(base: &Base) -> bool {
    base.batches().last().is_some_and(|b| b.max_speed() > 0.1)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn base_stops_within_200ms_when_the_commander_is_killed() {
    let clock = Arc::new(WallClock::new());
    let port = free_loopback_port().unwrap();
    let cmdr = commander(port).await;
    let base = start_base(port, clock.clone()).await;
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let guide = guide_at_50hz(cmdr.clone(), clock.clone(), stop.clone(), (0.4, 0.3));
    wait_until("base moving", Duration::from_secs(5), || moving(&base)).await;
    // Let the steering settle at full speed.
    tokio::time::sleep(Duration::from_millis(1200)).await;
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    let t_last = guide.await.unwrap();
    drop(cmdr); // the commander's process is gone
    tokio::time::sleep(Duration::from_millis(400)).await;

    let before: Vec<Batch> = base
        .batches()
        .into_iter()
        .filter(|b| b.t_ns <= t_last)
        .collect();
    let after = base.since(t_last);
    let moving_at_last = before.last().unwrap();
    assert!(moving_at_last.max_speed() > 0.3, "{moving_at_last:?}");
    let first_zero = after.iter().find(|b| b.max_speed() == 0.0).unwrap();
    let last_nonzero = after
        .iter()
        .take_while(|b| b.max_speed() > 0.0)
        .last()
        .copied()
        .unwrap_or(*moving_at_last);
    let stop_ms = (first_zero.t_ns - t_last) as f64 / 1e6;
    let last_nonzero_ms = last_nonzero.t_ns.saturating_sub(t_last) as f64 / 1e6;
    println!(
        "commander killed: last nonzero wheel frame +{last_nonzero_ms:.1} ms \
         ({:.3} m/s), first zero-speed frame +{stop_ms:.1} ms after the last command",
        last_nonzero.max_speed()
    );
    assert!(last_nonzero.t_ns < first_zero.t_ns);
    assert!(stop_ms <= 200.0, "stop took {stop_ms} ms");
    // Stays stopped, headings unchanged through the stop.
    for b in after.iter().filter(|b| b.t_ns >= first_zero.t_ns) {
        assert_eq!(b.max_speed(), 0.0);
        for (h, h0) in b.headings().iter().zip(moving_at_last.headings()) {
            assert!((h - h0).abs() < 1e-3, "heading moved: {h} vs {h0}");
        }
    }
    base.trigger.trigger();
    base.task.await.unwrap();
    drop(base.session);
}

/// Payloads that must never move the base.
fn hostile_payloads(clock: &WallClock, seq: &mut u64) -> Vec<(&'static str, Vec<u8>)> {
    let mut cmd = |stamp: u64, x: f64| {
        *seq += 1;
        CmdVel {
            header: Header::new(NodeName::new("guide").unwrap(), *seq, stamp),
            source: CmdSource::Guide,
            x_mps: x,
            y_mps: 0.0,
            yaw_radps: 0.0,
        }
    };
    let now = clock.now_ns();
    let raw = |c: &CmdVel| cbor4ii::serde::to_vec(Vec::new(), c).unwrap();
    let mut wrong_schema = cmd(now, 0.3);
    wrong_schema.header.schema = 2;
    vec![
        (names::RX_MALFORMED, vec![0xde, 0xad, 0xbe, 0xef, 0x00]),
        (names::RX_MALFORMED, b"{\"x_mps\": 0.3}".to_vec()),
        (names::RX_UNKNOWN_SCHEMA, raw(&wrong_schema)),
        (names::RX_INVALID, raw(&cmd(now, f64::NAN))),
        (names::RX_INVALID, raw(&cmd(now, f64::INFINITY))),
        (names::RX_INVALID, raw(&cmd(now, 42.0))),
        (
            names::RX_OVERSIZE,
            vec![0xa1; codec::MAX_PAYLOAD_BYTES + 10],
        ),
        (names::RX_STALE, raw(&cmd(now - 1_000 * MS, 0.3))),
        (names::RX_FUTURE, raw(&cmd(now + 1_000 * MS, 0.3))),
    ]
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn hostile_payloads_never_move_the_base_and_are_counted() {
    let clock = Arc::new(WallClock::new());
    let port = free_loopback_port().unwrap();
    let cmdr = commander(port).await;
    let diag = diag_watch(&cmdr).await;
    let base = start_base(port, clock.clone()).await;
    wait_until("diagnostics", Duration::from_secs(5), || {
        diag.lock().unwrap().is_some()
    })
    .await;
    // Block, not drop, under congestion: every payload must arrive to be counted.
    let publisher = cmdr
        .declare_publisher(keys().cmd_vel(CmdSource::Guide))
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .unwrap();
    let mut seq = 0;
    let rounds = 20;
    let mut expected = std::collections::BTreeMap::<&str, u64>::new();
    for _ in 0..rounds {
        for (counter, bytes) in hostile_payloads(&clock, &mut seq) {
            publisher.put(bytes).await.unwrap();
            *expected.entry(counter).or_default() += 1;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // A valid message, then its exact duplicate.
    let ok = CmdVel {
        header: Header::new(NodeName::new("guide").unwrap(), 10_000, clock.now_ns()),
        source: CmdSource::Guide,
        x_mps: 0.0,
        y_mps: 0.0,
        yaw_radps: 0.0,
    };
    let bytes = codec::encode(&ok).unwrap();
    publisher.put(bytes.clone()).await.unwrap();
    publisher.put(bytes).await.unwrap();
    *expected.entry(names::RX_DUPLICATE).or_default() += 1;

    let done = |d: &Diagnostics| {
        expected
            .iter()
            .all(|(n, v)| d.counter(n).unwrap_or(0) >= *v)
    };
    let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
    while !diag.lock().unwrap().as_ref().is_some_and(done) {
        assert!(
            tokio::time::Instant::now() < deadline,
            "counters: expected {expected:?}, got {:?}",
            diag.lock().unwrap().as_ref().map(|d| d.counters.clone())
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let d = diag.lock().unwrap().clone().unwrap();
    for (n, v) in &expected {
        println!("{n}: sent {v}, counted {}", d.counter(n).unwrap_or(0));
        assert_eq!(d.counter(n), Some(*v), "{n}");
    }
    assert_eq!(d.counter(names::RX_ACCEPTED), Some(1));
    assert!(d.gauge(names::LOOP_RATE_HZ).unwrap() > 50.0);
    let all = base.batches();
    assert!(all.len() > 50);
    assert!(all.iter().all(|b| b.max_speed() == 0.0), "the base moved");
    base.trigger.trigger();
    base.task.await.unwrap();
}

async fn put_estop(session: &zenoh::Session, clock: &WallClock, seq: u64, action: EStopAction) {
    let e = EStop {
        header: Header::new(NodeName::new("operator").unwrap(), seq, clock.now_ns()),
        action,
        reason: "test".into(),
    };
    session
        .put(keys().estop(), codec::encode(&e).unwrap())
        .await
        .unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn estop_latches_and_reset_needs_fresh_commands() {
    let clock = Arc::new(WallClock::new());
    let port = free_loopback_port().unwrap();
    let cmdr = commander(port).await;
    let base = start_base(port, clock.clone()).await;
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let guide = guide_at_50hz(cmdr.clone(), clock.clone(), stop.clone(), (0.3, 0.0));
    wait_until("base moving", Duration::from_secs(5), || moving(&base)).await;

    let t_engage = clock.now_ns();
    put_estop(&cmdr, &clock, 0, EStopAction::Engage).await;
    tokio::time::sleep(Duration::from_millis(600)).await;
    let after = base.since(t_engage);
    let first_zero = *after.iter().find(|b| b.max_speed() == 0.0).unwrap();
    println!(
        "e-stop: zero speed {:.1} ms after engage",
        (first_zero.t_ns - t_engage) as f64 / 1e6
    );
    assert!(first_zero.t_ns - t_engage < 50 * MS);
    let latched: Vec<Batch> = after
        .into_iter()
        .filter(|b| b.t_ns >= first_zero.t_ns)
        .collect();
    assert!(latched.len() > 30, "commands kept coming all along");
    assert!(latched.iter().all(|b| b.max_speed() == 0.0));
    assert!(latched.iter().all(|b| b.cmds.iter().all(|c| !c.enable)));

    // Silence the guide, reset: still stopped without fresh commands.
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    guide.await.unwrap();
    let t_reset = clock.now_ns();
    put_estop(&cmdr, &clock, 1, EStopAction::Reset).await;
    tokio::time::sleep(Duration::from_millis(400)).await;
    let after_reset = base.since(t_reset);
    assert!(after_reset.iter().all(|b| b.max_speed() == 0.0));
    assert!(after_reset.last().unwrap().cmds.iter().all(|c| c.enable));
    // Fresh commands: it moves again.
    let stop2 = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let guide2 = guide_at_50hz(cmdr.clone(), clock.clone(), stop2.clone(), (0.3, 0.0));
    wait_until("moving after reset", Duration::from_secs(5), || {
        moving(&base)
    })
    .await;
    stop2.store(true, std::sync::atomic::Ordering::SeqCst);
    guide2.await.unwrap();
    base.trigger.trigger();
    base.task.await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_restarted_base_comes_back_stopped() {
    let clock = Arc::new(WallClock::new());
    let port = free_loopback_port().unwrap();
    let cmdr = commander(port).await;
    let first = start_base(port, clock.clone()).await;
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let guide = guide_at_50hz(cmdr.clone(), clock.clone(), stop.clone(), (0.3, 0.2));
    wait_until("base moving", Duration::from_secs(5), || moving(&first)).await;
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    guide.await.unwrap();
    // Killed mid-run: no clean shutdown.
    first.task.abort();
    drop(first.session);

    let t_restart = clock.now_ns();
    let mut second = start_base(port, clock.clone()).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let b = second.batches();
    assert!(b.len() > 20);
    assert!(
        b.iter().all(|b| b.max_speed() == 0.0),
        "restarted base moved"
    );
    // Fresh commands move it, ramping from standstill.
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let guide = guide_at_50hz(cmdr.clone(), clock.clone(), stop.clone(), (0.3, 0.2));
    wait_until("moving after restart", Duration::from_secs(5), || {
        moving(&second)
    })
    .await;
    let first_motion = second
        .since(t_restart)
        .into_iter()
        .find(|b| b.max_speed() > 0.0)
        .unwrap();
    // From standstill under the 0.8 m/s² ramp: one step (dt ≤ 0.1 s) adds at most 0.08 m/s,
    // far below the ~0.3 m/s it was doing before the kill.
    assert!(first_motion.max_speed() < 0.08, "{first_motion:?}");
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    guide.await.unwrap();
    // Clean shutdown commands a stop.
    second.trigger.trigger();
    (&mut second.task).await.unwrap();
    tokio::time::sleep(Duration::from_millis(50)).await;
    let last = *second.batches().last().unwrap();
    assert_eq!(last.max_speed(), 0.0);
    assert!(last.cmds.iter().all(|c| !c.enable));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn odometry_holds_and_says_stale_when_the_wheel_modules_fall_silent() {
    let clock = Arc::new(WallClock::new());
    let port = free_loopback_port().unwrap();
    let cmdr = commander(port).await;
    let states = state_watch(&cmdr, clock.clone()).await;
    let base = start_base(port, clock.clone()).await;
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let guide = guide_at_50hz(cmdr.clone(), clock.clone(), stop.clone(), (0.3, 0.0));
    wait_until("base moving", Duration::from_secs(5), || moving(&base)).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let tracking = states.lock().unwrap().last().unwrap().1.clone();
    assert_eq!(tracking.odometry, Some(OdometryStatus::Tracking));
    assert!(tracking.twist.x_mps > 0.2, "{tracking:?}");
    // Every module falls silent while the guide keeps commanding 0.3 m/s.
    *base.silent.lock().unwrap() = vec![9, 10, 11, 12];
    let t_silent = clock.now_ns();
    tokio::time::sleep(Duration::from_millis(600)).await;
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    guide.await.unwrap();
    let after: Vec<(u64, BaseState)> = states
        .lock()
        .unwrap()
        .iter()
        .filter(|(t, _)| *t > t_silent)
        .cloned()
        .collect();
    let (t_stale, held) = after
        .iter()
        .find(|(_, s)| s.odometry == Some(OdometryStatus::Stale))
        .cloned()
        .expect("odometry never said stale");
    let x_then = after.first().unwrap().1.pose.x_m;
    println!(
        "stale reported {} ms after the silence; x {:.4} -> {:.4} m, last {:.4} m",
        (t_stale - t_silent) / MS,
        x_then,
        held.pose.x_m,
        after.last().unwrap().1.pose.x_m
    );
    // Reported within the 50 ms age limit plus two periods and scheduling slack.
    assert!(
        t_stale - t_silent < 120 * MS,
        "{} ms",
        (t_stale - t_silent) / MS
    );
    assert_eq!(held.twist.x_mps, 0.0);
    // From then on the pose never moves, stale or latched (the wheel fault at 300 ms).
    for (_, s) in after.iter().filter(|(t, _)| *t >= t_stale) {
        assert_eq!(s.pose, held.pose, "odometry moved on stale feedback");
        assert_ne!(s.odometry, Some(OdometryStatus::Tracking));
    }
    let last = &after.last().unwrap().1;
    assert_eq!(
        last.wheel_fault.map(|f| f.kind),
        Some(WheelFaultKind::Silent)
    );
    // At most the 50 ms age limit plus two periods of 0.3 m/s integrated after the silence.
    assert!(held.pose.x_m - x_then <= 0.3 * 0.08, "{held:?}");
    base.trigger.trigger();
    base.task.await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_base_started_with_a_wheel_module_missing_says_so_and_drives_only_once_it_is_heard() {
    let clock = Arc::new(WallClock::new());
    let port = free_loopback_port().unwrap();
    let cmdr = commander(port).await;
    let states = state_watch(&cmdr, clock.clone()).await;
    let diag = diag_watch(&cmdr).await;
    // Front-right (node 12) is not plugged in; the guide commands from the start.
    let base = start_base_with_silent(port, clock.clone(), &[12]).await;
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let guide = guide_at_50hz(cmdr.clone(), clock.clone(), stop.clone(), (0.3, 0.0));
    wait_until(
        "the missing module reported",
        Duration::from_secs(5),
        || {
            states.lock().unwrap().last().is_some_and(|(_, s)| {
                s.wheel_fault
                    == Some(WheelFaultState {
                        kind: WheelFaultKind::Missing,
                        can_node: Some(12),
                    })
            })
        },
    )
    .await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    guide.await.unwrap();
    let batches = base.batches();
    assert!(batches.len() > 50);
    assert!(
        batches.iter().all(|b| b.max_speed() == 0.0),
        "a wheel was driven with a module missing"
    );
    let states = states.lock().unwrap().clone();
    assert!(states.iter().all(|(_, s)| s.active_source.is_none()));
    assert!(
        states
            .iter()
            .all(|(_, s)| s.odometry == Some(OdometryStatus::NoFeedback))
    );
    wait_until("diagnostics", Duration::from_secs(2), || {
        diag.lock()
            .unwrap()
            .as_ref()
            .is_some_and(|d| gauge(d, "base.wheel_missing") == Some(1.0))
    })
    .await;
    let d = diag.lock().unwrap().clone().unwrap();
    assert!(counter(&d, "cmd_vel.ignored_wheels_unheard") > 0);
    assert_eq!(counter(&d, "base.wheel_missing"), 1);
    assert_eq!(
        gauge(&d, "base.wheel_fault_latched"),
        Some(0.0),
        "reported, not latched"
    );
    // Plugged in: the report clears and the guide's fresh commands drive the base.
    base.silent.lock().unwrap().clear();
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let guide = guide_at_50hz(cmdr.clone(), clock.clone(), stop.clone(), (0.3, 0.0));
    wait_until(
        "moving once every module is heard",
        Duration::from_secs(5),
        || moving(&base),
    )
    .await;
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    guide.await.unwrap();
    base.trigger.trigger();
    base.task.await.unwrap();
}

/// A node clock a test can step (forward or backward) or leave alone: true time + offset.
#[derive(Debug)]
struct SteppedClock {
    wall: Arc<WallClock>,
    offset_ns: AtomicI64,
}

impl Clock for SteppedClock {
    fn now_ns(&self) -> u64 {
        self.wall
            .now_ns()
            .saturating_add_signed(self.offset_ns.load(Ordering::SeqCst))
    }
}

/// After a clock step at `t_jump` (`what`): zero speed within 180 ms, no motion after it,
/// and the base still publishing its state at ~100 Hz (≥ 45 states in the 600 ms after).
fn assert_stopped_and_running(
    base: &Base,
    states: &Mutex<Vec<(u64, BaseState)>>,
    t_jump: u64,
    what: &str,
) {
    let stop_ns = stopped_after(base, t_jump).expect("never stopped");
    println!("clock stepped {what}: zero speed {} ms after", stop_ns / MS);
    assert!(stop_ns <= 180 * MS, "{what}: {} ms", stop_ns / MS);
    assert!(
        base.since(t_jump + stop_ns)
            .iter()
            .all(|b| b.max_speed() == 0.0),
        "{what}: moved again on commands outside its window"
    );
    let n = states
        .lock()
        .unwrap()
        .iter()
        .filter(|(t, _)| *t > t_jump)
        .count();
    assert!(n >= 45, "{what}: {n} states in 600 ms");
}

/// The first batch at zero speed after `t_ns`, and how long after it.
fn stopped_after(base: &Base, t_ns: u64) -> Option<u64> {
    base.since(t_ns)
        .iter()
        .find(|b| b.max_speed() == 0.0)
        .map(|b| b.t_ns - t_ns)
}

/// Clock trouble on the commander's side: its clock steps forward 1 s, back to true, back
/// 1 s, then drifts (10 % fast). Whatever it does, the base never acts on a command outside
/// its freshness window (stale or future), stops within 200 ms of the last one inside it,
/// keeps running at its rate (never frozen), and moves again on fresh commands.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_commander_whose_clock_steps_or_drifts_never_moves_the_base_on_bad_stamps() {
    let clock = Arc::new(WallClock::new());
    let port = free_loopback_port().unwrap();
    let cmdr = commander(port).await;
    let states = state_watch(&cmdr, clock.clone()).await;
    let diag = diag_watch(&cmdr).await;
    let base = start_base(port, clock.clone()).await;
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let offset = Arc::new(AtomicI64::new(0));
    let guide = guide_at_50hz_offset(
        cmdr.clone(),
        clock.clone(),
        stop.clone(),
        (0.3, 0.0),
        offset.clone(),
    );
    let ms = |v: i64| v * MS as i64;
    for (what, step_ns) in [("forward", ms(1_000)), ("backward", ms(-1_000))] {
        wait_until("base moving", Duration::from_secs(5), || moving(&base)).await;
        tokio::time::sleep(Duration::from_millis(300)).await;
        let t_jump = clock.now_ns();
        offset.store(step_ns, Ordering::SeqCst);
        tokio::time::sleep(Duration::from_millis(600)).await;
        // The last good command was sent at most 20 ms before the jump.
        assert_stopped_and_running(&base, &states, t_jump, &format!("commander {what}"));
        offset.store(0, Ordering::SeqCst);
    }
    // Drift: 10 % fast from now on; accepted while the offset is inside the 20 ms future
    // allowance (~200 ms), refused after.
    wait_until("base moving", Duration::from_secs(5), || moving(&base)).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let t_drift = clock.now_ns();
    let drifting = {
        let (o, c, stop) = (offset.clone(), clock.clone(), stop.clone());
        tokio::spawn(async move {
            while !stop.load(Ordering::SeqCst) {
                let elapsed = c.now_ns().saturating_sub(t_drift) as i64;
                o.store(elapsed / 10, Ordering::SeqCst);
                tokio::time::sleep(Duration::from_millis(2)).await;
            }
        })
    };
    tokio::time::sleep(Duration::from_millis(900)).await;
    let stop_ns = stopped_after(&base, t_drift).expect("never stopped on drift");
    println!(
        "commander clock drifting 10 %: zero speed {} ms after the drift began",
        stop_ns / MS
    );
    // Refused from ~200 ms on (20 ms allowance / 10 %), zero ≤ 160 ms after that.
    assert!(stop_ns <= 400 * MS, "{} ms", stop_ns / MS);
    assert!(
        stop_ns >= 150 * MS,
        "refused too early: {} ms",
        stop_ns / MS
    );
    stop.store(true, Ordering::SeqCst);
    guide.await.unwrap();
    drifting.await.unwrap();
    wait_until("diagnostics", Duration::from_secs(2), || {
        diag.lock()
            .unwrap()
            .as_ref()
            .is_some_and(|d| counter(d, names::RX_FUTURE) > 0 && counter(d, names::RX_STALE) > 0)
    })
    .await;
    let d = diag.lock().unwrap().clone().unwrap();
    println!(
        "rx.future {}, rx.stale {}, rx.accepted {}",
        counter(&d, names::RX_FUTURE),
        counter(&d, names::RX_STALE),
        counter(&d, "rx.accepted")
    );
    base.trigger.trigger();
    base.task.await.unwrap();
}

/// Clock trouble on the base's own side: its clock steps forward 1 s (every command now
/// looks 1 s old) or backward 1 s (from the future, and its own step time goes back). It
/// stops within 200 ms either way, never acts on the commands it now sees as stale or
/// future, and keeps stepping.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_base_whose_own_clock_steps_stops_and_keeps_running() {
    for (what, step_ns) in [
        ("forward", 1_000 * MS as i64),
        ("backward", -1_000 * MS as i64),
    ] {
        let clock = Arc::new(WallClock::new());
        let node_clock = Arc::new(SteppedClock {
            wall: clock.clone(),
            offset_ns: AtomicI64::new(0),
        });
        let port = free_loopback_port().unwrap();
        let cmdr = commander(port).await;
        let states = state_watch(&cmdr, clock.clone()).await;
        let base = start_base_on(port, clock.clone(), node_clock.clone(), &[]).await;
        let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let guide = guide_at_50hz(cmdr.clone(), clock.clone(), stop.clone(), (0.3, 0.0));
        wait_until("base moving", Duration::from_secs(5), || moving(&base)).await;
        tokio::time::sleep(Duration::from_millis(300)).await;
        let t_jump = clock.now_ns();
        node_clock.offset_ns.store(step_ns, Ordering::SeqCst);
        tokio::time::sleep(Duration::from_millis(600)).await;
        stop.store(true, Ordering::SeqCst);
        guide.await.unwrap();
        assert_stopped_and_running(&base, &states, t_jump, &format!("base {what}"));
        base.trigger.trigger();
        base.task.await.unwrap();
    }
}

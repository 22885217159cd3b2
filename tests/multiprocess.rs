//! The nodes as separate processes: the real `handguide` binary started once per node
//! (`handguide node sim|arm|guide|base --config deploy/nodes/...`), as the README's
//! multi-process commands do, on loopback with free ports and a namespace per test.
//!
//! - Lockstep across processes is deterministic: two multi-process runs of one scenario and
//!   seed write the same summary, field for field, and so does the embedded run.
//! - A node SIGKILLed mid-run and restarted comes back stopped and rejoins (lockstep, a
//!   steady scripted pull).
//! - SIGTERM or SIGINT stops every node safely: the base's last frames command zero speed
//!   with the power stages off, the arm's zero torque with them off, every node exits with
//!   success and takes its liveliness token with it; the simulator exits interrupted (130).

#![allow(missing_docs, clippy::unwrap_used, clippy::expect_used)]

mod support;

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use handguide_protocol::BusName;
use handguide_protocol::can::any::{AnyFrame, decode_any};
use handguide_protocol::codec;
use handguide_protocol::keys::{CanDirection, KeySpace};
use handguide_protocol::msg::{BaseState, CanFrames, CmdSource, CmdVel};
use support::{NodeProc, Robot, differences, read_summary};
use zenoh::sample::SampleKind;

const SHORT: &str = "sim/scenarios/mp-pull-left-short.toml";
const LONG: &str = "sim/scenarios/mp-pull-forward-long.toml";

/// Runs `scenario` with `seed` as four processes in lockstep; returns the summary JSON.
fn multiprocess_run(test: &str, ns: &str, scenario: &str, seed: u64) -> serde_json::Value {
    let mut robot = Robot::new(test, ns);
    let summary = robot.dir.join("summary.json");
    let seed = seed.to_string();
    let summary_arg = summary.display().to_string();
    let start = Instant::now();
    robot.start_all(&[
        "--scenario",
        scenario,
        "--seed",
        &seed,
        "--summary",
        &summary_arg,
    ]);
    let status = robot.proc("sim").wait_timeout(Duration::from_secs(300));
    let logs = robot.logs();
    assert!(
        status.is_some_and(|s| s.success()),
        "sim node: {status:?}\n{logs}"
    );
    eprintln!(
        "{test}: multi-process lockstep run in {:.1} s wall",
        start.elapsed().as_secs_f64()
    );
    read_summary(&summary)
}

/// The same run embedded (`handguide sim`, one process).
fn embedded_run(test: &str, scenario: &str, seed: u64) -> serde_json::Value {
    let dir = support::scratch(test);
    let summary = dir.join("summary.json");
    let seed = seed.to_string();
    let summary_arg = summary.display().to_string();
    let mut p = NodeProc::spawn(
        &dir,
        "embedded",
        &[
            "sim".into(),
            "--scenario".into(),
            scenario.into(),
            "--seed".into(),
            seed,
            "--summary".into(),
            summary_arg,
        ],
    );
    let status = p.wait_timeout(Duration::from_secs(300));
    assert!(
        status.is_some_and(|s| s.success()),
        "handguide sim: {status:?}\n{}",
        p.log_tail(20)
    );
    read_summary(&summary)
}

#[test]
fn lockstep_across_processes_gives_the_same_summary() {
    let a = multiprocess_run("det-a", "hgmp1a", SHORT, 5);
    let b = multiprocess_run("det-b", "hgmp1b", SHORT, 5);
    // The run did something worth comparing: it moved and turned (the left gripper pulled
    // ahead and to the left: counter-clockwise; measured 0.31 m, 0.22 rad).
    let x = a["final_pose"]["x_m"].as_f64().unwrap();
    let yaw = a["final_pose"]["yaw_rad"].as_f64().unwrap();
    assert!(x > 0.05 && yaw > 0.02, "{a:#}");
    assert_eq!(a["sim_steps"], 2000, "{a:#}");
    let d = differences(&a, &b);
    assert!(
        d.is_empty(),
        "two multi-process runs differ:\n{}",
        d.join("\n")
    );
    let e = embedded_run("det-e", SHORT, 5);
    let d = differences(&a, &e);
    assert!(
        d.is_empty(),
        "multi-process and embedded runs differ:\n{}",
        d.join("\n")
    );
}

/// What the observer saw: base states, guide commands, liveliness changes (all in arrival
/// order; stamps are simulated time).
struct Watch {
    states_sub: Sub,
    guide_sub: Sub,
    tokens_sub: Sub,
    states: Vec<BaseState>,
    guide_cmds: Vec<CmdVel>,
    tokens: Vec<(Instant, String, SampleKind)>,
}

type Sub = zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>;

fn moving(s: &BaseState) -> bool {
    s.twist.x_mps > 0.03
}

fn wheels_stopped(s: &BaseState) -> bool {
    s.wheels.iter().all(|w| w.speed_cmd_mps == 0.0)
}

impl Watch {
    async fn new(robot: &Robot, obs: &zenoh::Session) -> Watch {
        let keys = handguide_protocol::keys::KeySpace::new(&robot.ns).unwrap();
        Watch {
            states_sub: obs.declare_subscriber(keys.base_state()).await.unwrap(),
            guide_sub: obs
                .declare_subscriber(keys.cmd_vel(CmdSource::Guide))
                .await
                .unwrap(),
            tokens_sub: obs
                .liveliness()
                .declare_subscriber(keys.alive_any())
                .await
                .unwrap(),
            states: Vec::new(),
            guide_cmds: Vec::new(),
            tokens: Vec::new(),
        }
    }

    /// Collects until `until` holds (true) or `timeout` of wall time (false).
    async fn until(&mut self, timeout: Duration, mut until: impl FnMut(&Watch) -> bool) -> bool {
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            if until(self) {
                return true;
            }
            tokio::select! {
                s = self.states_sub.recv_async() => {
                    if let Ok(m) = codec::decode::<BaseState>(&s.unwrap().payload().to_bytes()) {
                        self.states.push(m);
                    }
                }
                s = self.guide_sub.recv_async() => {
                    if let Ok(m) = codec::decode::<CmdVel>(&s.unwrap().payload().to_bytes()) {
                        self.guide_cmds.push(m);
                    }
                }
                s = self.tokens_sub.recv_async() => {
                    let s = s.unwrap();
                    let name = s.key_expr().as_str().rsplit('/').next().unwrap_or("").to_owned();
                    self.tokens.push((Instant::now(), name, s.kind()));
                }
                _ = tokio::time::sleep_until(deadline) => return false,
            }
        }
    }

    fn token_since(&self, since: Instant, node: &str, kind: SampleKind) -> bool {
        self.tokens
            .iter()
            .any(|(t, n, k)| *t >= since && n == node && *k == kind)
    }

    /// Waits for the base to move (twist > 0.03 m/s forward) under the guide.
    async fn until_moving(&mut self, robot: &Robot, what: &str) {
        let ok = self
            .until(Duration::from_secs(60), |w| {
                w.states
                    .last()
                    .is_some_and(|b| b.active_source == Some(CmdSource::Guide) && moving(b))
            })
            .await;
        assert!(
            ok,
            "{what}: the base did not move under the guide; last state {:?}\n{}",
            self.states.last(),
            robot.logs()
        );
    }

    /// SIGKILLs `node` and waits for its liveliness token to go.
    async fn kill(&mut self, robot: &mut Robot, node: &str) {
        let killed = Instant::now();
        robot.kill(node);
        let ok = self
            .until(Duration::from_secs(10), |w| {
                w.token_since(killed, node, SampleKind::Delete)
            })
            .await;
        assert!(ok, "{node}: its liveliness token stayed\n{}", robot.logs());
    }

    /// Restarts `node` and waits for its token to reappear.
    async fn restart(&mut self, robot: &mut Robot, node: &str) {
        let restarted = Instant::now();
        robot.start_node(node);
        let ok = self
            .until(Duration::from_secs(60), |w| {
                w.token_since(restarted, node, SampleKind::Put)
            })
            .await;
        assert!(ok, "{node}: no token after the restart\n{}", robot.logs());
    }
}

/// Lockstep: while a participant is gone the simulator goes on without it; a restarted one
/// joins at the current tick (docs/NODES.md).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_base_comes_back_stopped_and_rejoins() {
    let mut robot = Robot::new("restart-base", "hgmp2");
    let obs = robot.observer().await;
    let mut w = Watch::new(&robot, &obs).await;
    robot.start_all(&["--scenario", LONG]);
    w.until_moving(&robot, "start").await;

    // SIGKILL the base while it moves (well above the first steps' speeds); restart it
    // while the guide keeps commanding.
    let ok = w
        .until(Duration::from_secs(60), |w| {
            w.states
                .last()
                .is_some_and(|b| b.wheels[0].speed_cmd_mps > 0.08)
        })
        .await;
    assert!(ok, "the base did not speed up\n{}", robot.logs());
    let speed_before = w.states.last().unwrap().wheels[0].speed_cmd_mps;
    w.kill(&mut robot, "base").await;
    w.states.clear();
    let before = w.guide_cmds.len();
    w.restart(&mut robot, "base").await;
    let ok = w
        .until(Duration::from_secs(60), |w| {
            w.states.len() >= 3 && w.guide_cmds.len() > before + 3
        })
        .await;
    assert!(ok, "no states from the new base\n{}", robot.logs());
    // The new node's first state (seq 0): a fresh node (odometry and counts start over), and
    // the commanded speed ramping from zero at the drive acceleration limit on the guide's
    // fresh commands (0.8 m/s² × 10 ms = 0.008 m/s a step), not resuming the old node's
    // speed. (The wheels themselves may still be rolling down: the modules stop them
    // 50 ms after the old node's last command, at their own deceleration.)
    let first = &w.states[0];
    assert_eq!(
        first.header.seq, 0,
        "not the new node's first state: {first:?}"
    );
    assert_eq!(first.reorientation_count, 0, "{first:?}");
    // Odometry from 0 (one 10 ms step of the still-rolling wheels at most: < 5 mm).
    assert!(
        first.pose.x_m.abs() < 0.005 && first.pose.y_m.abs() < 0.005,
        "{first:?}"
    );
    assert!(speed_before > 0.05, "{speed_before}");
    let max_step_mps = 0.8 * 0.010 + 1e-9;
    for s in &w.states[..3] {
        match s.active_source {
            None => assert!(wheels_stopped(s), "no command, yet moving: {s:?}"),
            Some(src) => assert_eq!(src, CmdSource::Guide, "{s:?}"),
        }
    }
    for (k, s) in w.states[..3].iter().enumerate() {
        for wh in &s.wheels {
            assert!(
                wh.speed_cmd_mps.abs() <= (k + 1) as f64 * max_step_mps,
                "step {k}: not ramping from standstill: {s:?}"
            );
        }
    }
    eprintln!(
        "restarted base: first state {:?}, {:.3} m/s commanded (the old node: {speed_before:.3})",
        first.mode, first.wheels[0].speed_cmd_mps
    );
    // It rejoins: lockstep goes on with it, it keeps obeying the guide and commands the
    // wheels up to the guide's speed.
    let ok = w
        .until(Duration::from_secs(60), |w| {
            w.states.last().is_some_and(|b| {
                b.active_source == Some(CmdSource::Guide) && b.wheels[0].speed_cmd_mps > 0.08
            })
        })
        .await;
    assert!(
        ok,
        "the new base does not follow the guide\n{}",
        robot.logs()
    );
    drop(obs);
}

/// The whole rejoin: the restarted base moves the robot again. The simulated wheel modules
/// latch `CommandTimeout` 50 ms after the old node's last command (as the real ones do); the
/// new base hears them report that host-caused fault and sends `ResetFault` + `Start`
/// (docs/NODES.md, "Wheel-module faults"), then follows the guide.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_base_moves_the_robot_again() {
    let mut robot = Robot::new("restart-base-moves", "hgmp4");
    let obs = robot.observer().await;
    let mut w = Watch::new(&robot, &obs).await;
    robot.start_all(&["--scenario", LONG]);
    w.until_moving(&robot, "start").await;
    w.kill(&mut robot, "base").await;
    w.states.clear();
    w.restart(&mut robot, "base").await;
    w.until_moving(&robot, "after the base's restart").await;
    drop(obs);
}

/// The guide killed: the base commands zero wheel speed within 200 ms (simulated) of the
/// guide's last command, headings kept; the guide restarted: the robot moves again. Then
/// the same for the arm node (its joint modules faulted by host silence are reset).
///
/// Once ignored as flaky (the lockstep stalled for good right after the restarted guide or
/// arm joined): a participant repeated its acknowledgement on a repeated clock only when it
/// covered the repeated tick, so a waiting successor's acknowledgement of the previous tick,
/// put before the restarted node existed, never reached it (docs/NODES.md, "Leaving and
/// rejoining"; the unit tests in `nodes/src/clock/lockstep.rs` reproduce both stalls).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_guide_or_arm_rejoins_and_the_base_follows_again() {
    let mut robot = Robot::new("restart-guide-arm", "hgmp3");
    let obs = robot.observer().await;
    let mut w = Watch::new(&robot, &obs).await;
    robot.start_all(&["--scenario", LONG]);
    w.until_moving(&robot, "start").await;

    w.kill(&mut robot, "guide").await;
    // Wait for the stop (the simulator goes on without the guide).
    let ok = w
        .until(Duration::from_secs(60), |w| {
            w.states.last().is_some_and(|b| {
                wheels_stopped(b)
                    && w.guide_cmds
                        .last()
                        .is_some_and(|c| b.header.stamp_ns > c.header.stamp_ns + 250_000_000)
            })
        })
        .await;
    assert!(ok, "the base did not stop\n{}", robot.logs());
    let last_cmd = w.guide_cmds.last().unwrap().clone();
    let after: Vec<&BaseState> = w
        .states
        .iter()
        .filter(|b| b.header.stamp_ns > last_cmd.header.stamp_ns)
        .collect();
    let first_zero = after.iter().find(|b| wheels_stopped(b)).unwrap();
    let latency_ms = (first_zero.header.stamp_ns - last_cmd.header.stamp_ns) as f64 * 1e-6;
    assert!(
        latency_ms <= 200.0,
        "zero wheel speed {latency_ms} ms after the guide's last command"
    );
    // Headings kept from the last state before the stop through the stop.
    let before_stop = after[0];
    for (a, b) in before_stop.wheels.iter().zip(&first_zero.wheels) {
        assert!(
            (a.steer_cmd_rad - b.steer_cmd_rad).abs() < 1e-6,
            "{before_stop:?} vs {first_zero:?}"
        );
    }
    eprintln!("guide killed: zero wheel speed {latency_ms:.0} ms after its last command");

    w.restart(&mut robot, "guide").await;
    w.until_moving(&robot, "after the guide's restart").await;

    w.kill(&mut robot, "arm").await;
    let killed_at = w.states.last().map_or(0, |b| b.header.stamp_ns);
    let ok = w
        .until(Duration::from_secs(60), |w| {
            w.states
                .last()
                .is_some_and(|b| wheels_stopped(b) && b.header.stamp_ns > killed_at + 300_000_000)
        })
        .await;
    assert!(
        ok,
        "the base did not stop without the arm\n{}",
        robot.logs()
    );
    w.restart(&mut robot, "arm").await;
    w.until_moving(&robot, "after the arm's restart").await;
    drop(obs);
}

type Ring = zenoh::pubsub::Subscriber<zenoh::handlers::RingChannelHandler<zenoh::sample::Sample>>;

/// The last setpoint and enable flag each device was sent, by node id.
type LastCommands = BTreeMap<u8, (f64, bool)>;

/// The last command each device was sent in the batches still in `ring` (the newest 256):
/// wheels `(drive, enable)`, joints `(torque, enable)`.
fn last_commands(ring: &Ring) -> (LastCommands, LastCommands) {
    let (mut wheels, mut joints) = (BTreeMap::new(), BTreeMap::new());
    while let Ok(Some(s)) = ring.try_recv() {
        let Ok(batch) = codec::decode::<CanFrames>(&s.payload().to_bytes()) else {
            continue;
        };
        for f in &batch.frames {
            match decode_any(&f.frame) {
                Ok(AnyFrame::WheelCommand(n, c)) => {
                    wheels.insert(n.get(), (c.drive_mps, c.enable));
                }
                Ok(AnyFrame::JointCommand(n, c)) => {
                    joints.insert(n.get(), (c.torque_nm, c.enable));
                }
                _ => {}
            }
        }
    }
    (wheels, joints)
}

/// `count` devices, each last sent a zero setpoint with its power stage off.
fn all_off(what: &str, last: &LastCommands, count: usize) {
    assert_eq!(last.len(), count, "{what}s: {last:?}");
    for (n, (setpoint, enable)) in last {
        assert!(
            *setpoint == 0.0 && !*enable,
            "{what} {n}: setpoint {setpoint}, enable {enable}"
        );
    }
}

/// SIGTERM / SIGINT → a safe stop, for every node, while the robot walks under the guide:
/// each node exits with success within 10 s and its liveliness token goes; the guide
/// (signalled first, while it commands) publishes nothing after it is gone; the base's last
/// frames on its bus command zero speed with the power stages off (every wheel), the arm's
/// zero torque with the power stages off (every joint); the simulator, signalled last,
/// exits with the interrupted status 130.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_or_sigint_stops_every_node_safely() {
    let mut robot = Robot::new("signals", "hgmp5");
    let obs = robot.observer().await;
    let mut w = Watch::new(&robot, &obs).await;
    let keys = KeySpace::new(&robot.ns).unwrap();
    let ring = |bus: &str| {
        let key = keys.can_bus(&BusName::new(bus).unwrap(), CanDirection::ToDevices);
        obs.declare_subscriber(key)
            .with(zenoh::handlers::RingChannel::new(256))
    };
    let base_bus = ring("base").await.unwrap();
    let torso_bus = ring("torso").await.unwrap();
    // The long pull made an hour long, so that the simulator, left alone, is still running
    // when it is signalled last.
    let hour = robot.dir.join("pull-forward-hour.toml");
    let text = std::fs::read_to_string(support::root().join(LONG)).unwrap();
    std::fs::write(&hour, text.replace("20.0", "3600.0")).unwrap();
    robot.start_all(&["--scenario", &hour.display().to_string()]);
    w.until_moving(&robot, "start").await;

    // The guide first, while it commands the robot; then the base, the arm, the teleop node.
    for (node, sig) in [
        ("guide", "TERM"),
        ("base", "INT"),
        ("arm", "TERM"),
        ("teleop", "INT"),
    ] {
        let asked = Instant::now();
        robot.proc(node).signal(sig);
        let status = robot.proc(node).wait_timeout(Duration::from_secs(10));
        assert!(
            status.is_some_and(|s| s.success()),
            "{node} after SIG{sig}: {status:?}\n{}",
            robot.logs()
        );
        let ok = w
            .until(Duration::from_secs(10), |w| {
                w.token_since(asked, node, SampleKind::Delete)
            })
            .await;
        assert!(
            ok,
            "{node}: its token stayed after SIG{sig}\n{}",
            robot.logs()
        );
        eprintln!(
            "{node}: SIG{sig} → exit {status:?} in {:.0} ms",
            asked.elapsed().as_secs_f64() * 1e3
        );
        // What the node last told its devices (nothing else sends on its bus).
        match node {
            "base" => all_off("wheel", &last_commands(&base_bus).0, 4),
            "arm" => all_off("joint", &last_commands(&torso_bus).1, 8),
            "guide" => {
                // What it put before it left may still be arriving: then nothing more.
                w.until(Duration::from_millis(300), |_| false).await;
                let before = w.guide_cmds.len();
                assert!(before > 0, "the guide never commanded");
                w.until(Duration::from_millis(500), |_| false).await;
                assert_eq!(
                    w.guide_cmds.len(),
                    before,
                    "the guide published after it left"
                );
            }
            _ => {}
        }
    }
    robot.proc("sim").signal("TERM");
    let status = robot.proc("sim").wait_timeout(Duration::from_secs(10));
    assert_eq!(
        status.and_then(|s| s.code()),
        Some(130),
        "sim after SIGTERM: {status:?}\n{}",
        robot.logs()
    );
    drop(obs);
}

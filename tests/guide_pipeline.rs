//! The guide node over real Zenoh sessions on loopback, no simulator: joint states that
//! correspond to a known static pull at the grippers (computed from the control crate's
//! kinematics, `q = q_ref + J(q)ᵀ f / k` on the stiff joints) in, the guide's `CmdVel` out;
//! and the guide killed mid-run with a base node on a loopback CAN bus.
//!
//! Topology: the test's hub session listens on a free port and plays the arm node (joint
//! states) and the observer (commands); node sessions listen on their own ports and connect
//! to the hub and to each other.

#![allow(clippy::unwrap_used)]

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use handguide::base::{BaseNodeConfig, run_base_node};
use handguide::can_backend::{CanEvent, LoopbackBackend, ideal_wheel_replies};
use handguide::clock::{Clock, WallClock};
use handguide::guide::{GuideNodeConfig, run_guide_node};
use handguide::runtime::{NodeContext, ShutdownTrigger, shutdown_pair};
use handguide::zenoh_config::{free_loopback_port, loopback_config};
use handguide_control::kinematics::ArmModel;
use handguide_cores::guide::statics::pose_under_pull;
use handguide_protocol::can::{AnyFrame, WheelCommand, decode_any};
use handguide_protocol::codec;
use handguide_protocol::keys::KeySpace;
use handguide_protocol::msg::{ArmSide, ArmWrench, CmdSource, CmdVel, JointState, joint_values};
use handguide_protocol::robot::{JointRole, RobotDescription};
use handguide_protocol::{Header, NodeName};
use nalgebra::Vector3;
use tokio::task::JoinHandle;

const LEVEL: f64 = -0.45;

fn keys() -> KeySpace {
    KeySpace::new("hgguide").unwrap()
}

/// The joint angles of `side` held at `tilt` and pulled at the gripper by `pull`.
fn pose(side: ArmSide, tilt: f64, pull: [f64; 3]) -> Vec<f64> {
    let robot = RobotDescription::irl1();
    let f = Vector3::new(pull[0], pull[1], pull[2]);
    pose_under_pull(robot.arms.get(side), robot.gravity_mps2, tilt, f)
        .unwrap()
        .0
}

struct Node {
    task: JoinHandle<()>,
    trigger: ShutdownTrigger,
    session: zenoh::Session,
}

async fn node_session(listen: u16, connect: &[u16]) -> zenoh::Session {
    zenoh::open(loopback_config(Some(listen), connect).unwrap())
        .await
        .unwrap()
}

async fn start_guide(listen: u16, connect: &[u16], clock: Arc<WallClock>) -> Node {
    let session = node_session(listen, connect).await;
    // The paper's condition (Table II gains, the linear law, the paper's estimator): these
    // tests check the pipeline over Zenoh pose by pose, and the linear law settles within a
    // step where the default admittance takes seconds.
    let config = GuideNodeConfig {
        namespace: keys().namespace().to_owned(),
        estimator_mode: "paper".into(),
        gain_set: "paper".into(),
        ..GuideNodeConfig::default()
    };
    let (trigger, shutdown) = shutdown_pair();
    let ctx = NodeContext { clock, shutdown };
    let s = session.clone();
    let task = tokio::spawn(async move {
        run_guide_node(config, s, ctx).await.unwrap();
    });
    Node {
        task,
        trigger,
        session,
    }
}

/// What the joint-state publisher sends for each arm (`None`: that arm is silent).
type Poses = Arc<Mutex<[Option<Vec<f64>>; 2]>>;

/// Publishes both arms' joint states at 200 Hz on `session` until `stop`; returns the stamp
/// of the last one sent.
fn arm_publisher(
    session: zenoh::Session,
    clock: Arc<WallClock>,
    poses: Poses,
    stop: Arc<AtomicBool>,
) -> JoinHandle<u64> {
    tokio::spawn(async move {
        let pubs = [
            session
                .declare_publisher(keys().joint_state(ArmSide::Left))
                .await
                .unwrap(),
            session
                .declare_publisher(keys().joint_state(ArmSide::Right))
                .await
                .unwrap(),
        ];
        let mut seq = 0;
        let mut last = 0;
        let mut tick = tokio::time::interval(Duration::from_millis(5));
        while !stop.load(Ordering::SeqCst) {
            tick.tick().await;
            let now = clock.now_ns();
            let current = poses.lock().unwrap().clone();
            for (i, side) in ArmSide::BOTH.into_iter().enumerate() {
                let Some(q) = &current[i] else { continue };
                let js = JointState {
                    header: Header::new(NodeName::new("arm").unwrap(), seq, now),
                    side,
                    position_rad: joint_values(q).unwrap(),
                    velocity_radps: joint_values(&vec![0.0; q.len()]).unwrap(),
                    torque_nm: joint_values(&vec![0.0; q.len()]).unwrap(),
                };
                pubs[i].put(codec::encode(&js).unwrap()).await.unwrap();
                last = now;
            }
            seq += 1;
        }
        last
    })
}

/// Every guide command received, with its receive time.
type Cmds = Arc<Mutex<Vec<(u64, CmdVel)>>>;

async fn cmd_watch(session: &zenoh::Session, clock: Arc<WallClock>) -> Cmds {
    let log: Cmds = Arc::new(Mutex::new(Vec::new()));
    let l = log.clone();
    let sub = session
        .declare_subscriber(keys().cmd_vel(CmdSource::Guide))
        .await
        .unwrap();
    tokio::spawn(async move {
        while let Ok(s) = sub.recv_async().await {
            if let Ok(c) = codec::decode::<CmdVel>(&s.payload().to_bytes()) {
                l.lock().unwrap().push((clock.now_ns(), c));
            }
        }
    });
    log
}

async fn wrench_watch(session: &zenoh::Session) -> Arc<Mutex<Vec<ArmWrench>>> {
    let log = Arc::new(Mutex::new(Vec::new()));
    let l = log.clone();
    let sub = session
        .declare_subscriber(format!("{}/torso/arm/*/wrench", keys().namespace()))
        .await
        .unwrap();
    tokio::spawn(async move {
        while let Ok(s) = sub.recv_async().await {
            if let Ok(w) = codec::decode::<ArmWrench>(&s.payload().to_bytes()) {
                l.lock().unwrap().push(w);
            }
        }
    });
    log
}

async fn wait_until(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let deadline = tokio::time::Instant::now() + timeout;
    while !f() {
        assert!(tokio::time::Instant::now() < deadline, "timed out: {what}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

/// The latest command after the guide has seen `poses` for a while.
async fn settled_cmd(
    poses: &Poses,
    cmds: &Cmds,
    clock: &WallClock,
    set: [Option<Vec<f64>>; 2],
) -> CmdVel {
    *poses.lock().unwrap() = set;
    // Wait out the old joint states (≤ 50 ms stale window) and a few steps.
    tokio::time::sleep(Duration::from_millis(150)).await;
    let t = clock.now_ns() - 30_000_000;
    let log = cmds.lock().unwrap();
    let recent: Vec<&CmdVel> = log.iter().filter(|(r, _)| *r > t).map(|(_, c)| c).collect();
    assert!(recent.len() >= 2, "no recent commands");
    recent.last().copied().unwrap().clone()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn pulls_on_the_arms_become_guide_commands_and_silence_becomes_nothing() {
    let clock = Arc::new(WallClock::new());
    let (hub_port, guide_port) = (free_loopback_port().unwrap(), free_loopback_port().unwrap());
    let hub = node_session(hub_port, &[]).await;
    let cmds = cmd_watch(&hub, clock.clone()).await;
    let wrenches = wrench_watch(&hub).await;
    let guide = start_guide(guide_port, &[hub_port], clock.clone()).await;

    let poses: Poses = Arc::new(Mutex::new([None, None]));
    let stop = Arc::new(AtomicBool::new(false));
    let publisher = arm_publisher(hub.clone(), clock.clone(), poses.clone(), stop.clone());
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(
        cmds.lock().unwrap().is_empty(),
        "commands before any joint state"
    );

    let forward = [15.0, 0.0, 0.0];
    let rest = |s| pose(s, LEVEL, [0.0; 3]);
    let pulled = |s| pose(s, LEVEL, forward);
    wait_until("first command", Duration::from_secs(5), || {
        *poses.lock().unwrap() = [Some(rest(ArmSide::Left)), Some(rest(ArmSide::Right))];
        !cmds.lock().unwrap().is_empty()
    })
    .await;

    let both = settled_cmd(
        &poses,
        &cmds,
        &clock,
        [Some(pulled(ArmSide::Left)), Some(pulled(ArmSide::Right))],
    )
    .await;
    let left = settled_cmd(
        &poses,
        &cmds,
        &clock,
        [Some(pulled(ArmSide::Left)), Some(rest(ArmSide::Right))],
    )
    .await;
    let right = settled_cmd(
        &poses,
        &cmds,
        &clock,
        [Some(rest(ArmSide::Left)), Some(pulled(ArmSide::Right))],
    )
    .await;
    let up = 0.9;
    let tilted = settled_cmd(
        &poses,
        &cmds,
        &clock,
        [
            Some(pose(ArmSide::Left, up, forward)),
            Some(pose(ArmSide::Right, up, forward)),
        ],
    )
    .await;
    println!(
        "15 N forward pull, paper mode: both {:.3} m/s yaw {:+.1e}; left {:.3} m/s {:+.3} rad/s; \
         right {:.3} m/s {:+.3} rad/s; both tilted to {up} rad {:.3} m/s",
        both.x_mps,
        both.yaw_radps,
        left.x_mps,
        left.yaw_radps,
        right.x_mps,
        right.yaw_radps,
        tilted.x_mps
    );
    assert!(both.x_mps > 0.1 && both.yaw_radps.abs() < 1e-6, "{both:?}");
    assert!(
        left.x_mps > 0.03 && left.yaw_radps < -0.01,
        "left: {left:?}"
    );
    assert!(
        right.x_mps > 0.03 && right.yaw_radps > 0.01,
        "right: {right:?}"
    );
    assert!((left.yaw_radps + right.yaw_radps).abs() < 1e-6);
    assert!(
        tilted.x_mps < 0.2 * both.x_mps,
        "tilted {tilted:?} vs level {both:?}"
    );
    {
        let w = wrenches.lock().unwrap();
        assert!(
            w.iter()
                .any(|w| w.side == ArmSide::Left && w.valid && w.force_base_n[0] > 1.0)
        );
        assert!(w.iter().any(|w| w.side == ArmSide::Right));
    }

    // One arm stale: the other alone commands.
    let one = settled_cmd(&poses, &cmds, &clock, [Some(pulled(ArmSide::Left)), None]).await;
    assert!((one.x_mps - left.x_mps).abs() < 1e-9 && (one.yaw_radps - left.yaw_radps).abs() < 1e-9);

    // Stop publishing joint states: no command later than 100 ms after the last one.
    *poses.lock().unwrap() = [Some(pulled(ArmSide::Left)), Some(pulled(ArmSide::Right))];
    tokio::time::sleep(Duration::from_millis(100)).await;
    stop.store(true, Ordering::SeqCst);
    let t_last_js = publisher.await.unwrap();
    tokio::time::sleep(Duration::from_millis(400)).await;
    let log = cmds.lock().unwrap().clone();
    let (last_rx, last_cmd) = log.last().unwrap();
    let silent_after_ms = (*last_rx as f64 - t_last_js as f64) / 1e6;
    let stamp_after_ms = (last_cmd.header.stamp_ns as f64 - t_last_js as f64) / 1e6;
    println!(
        "joint states stopped: last guide command stamped +{stamp_after_ms:.1} ms, received \
         +{silent_after_ms:.1} ms after the last joint state"
    );
    assert!(silent_after_ms <= 100.0, "{silent_after_ms} ms");
    assert!(
        last_cmd.x_mps > 0.1,
        "the last command was still a live one"
    );

    guide.trigger.trigger();
    guide.task.await.unwrap();
    drop(guide.session);
}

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
}

/// A base node on a loopback CAN bus whose wheel command batches are logged with their time
/// (the helper of tests/base_watchdog.rs).
async fn start_base(
    listen: u16,
    connect: &[u16],
    clock: Arc<WallClock>,
) -> (Node, Arc<Mutex<Vec<Batch>>>) {
    let session = node_session(listen, connect).await;
    let config = BaseNodeConfig {
        namespace: keys().namespace().to_owned(),
        ..BaseNodeConfig::default()
    };
    let (can, mut peer) = LoopbackBackend::pair();
    let (trigger, shutdown) = shutdown_pair();
    let ctx = NodeContext {
        clock: clock.clone(),
        shutdown,
    };
    let batches = Arc::new(Mutex::new(Vec::new()));
    let log = batches.clone();
    tokio::spawn(async move {
        let mut cur: Vec<WheelCommand> = Vec::new();
        let mut t0 = 0;
        while let Some(f) = peer.from_node.recv().await {
            // Ideal wheel modules answer, so the base hears every wheel it drives.
            for r in ideal_wheel_replies(&[f]) {
                let _ = peer.to_node.send(CanEvent::Frame(r));
            }
            if let Ok(AnyFrame::WheelCommand(node, cmd)) = decode_any(&f) {
                if node.get() == 9 {
                    cur.clear();
                    t0 = clock.now_ns();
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
    (
        Node {
            task,
            trigger,
            session,
        },
        batches,
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn base_stops_within_200ms_when_the_guide_is_killed() {
    let clock = Arc::new(WallClock::new());
    let hub_port = free_loopback_port().unwrap();
    let base_port = free_loopback_port().unwrap();
    let guide_port = free_loopback_port().unwrap();
    let hub = node_session(hub_port, &[]).await;
    let cmds = cmd_watch(&hub, clock.clone()).await;
    let (base, batches) = start_base(base_port, &[hub_port], clock.clone()).await;
    let guide = start_guide(guide_port, &[hub_port, base_port], clock.clone()).await;
    let forward = [15.0, 0.0, 0.0];
    let poses: Poses = Arc::new(Mutex::new([
        Some(pose(ArmSide::Left, LEVEL, forward)),
        Some(pose(ArmSide::Right, LEVEL, forward)),
    ]));
    let stop = Arc::new(AtomicBool::new(false));
    let publisher = arm_publisher(hub.clone(), clock.clone(), poses, stop.clone());
    wait_until("base moving", Duration::from_secs(10), || {
        batches
            .lock()
            .unwrap()
            .last()
            .is_some_and(|b| b.max_speed() > 0.1)
    })
    .await;
    tokio::time::sleep(Duration::from_millis(800)).await;

    // Killed: no clean shutdown, its session gone. The arm keeps publishing.
    guide.task.abort();
    let _ = guide.task.await;
    drop(guide.session);
    tokio::time::sleep(Duration::from_millis(400)).await;
    let t_last = cmds
        .lock()
        .unwrap()
        .iter()
        .map(|(_, c)| c.header.stamp_ns)
        .max()
        .unwrap();
    let all = batches.lock().unwrap().clone();
    let before = all.iter().rfind(|b| b.t_ns <= t_last).unwrap();
    let first_zero = all
        .iter()
        .find(|b| b.t_ns > t_last && b.max_speed() == 0.0)
        .unwrap();
    let stop_ms = (first_zero.t_ns - t_last) as f64 / 1e6;
    println!(
        "guide killed at {:.3} m/s wheel speed: first zero-speed wheel frame +{stop_ms:.1} ms \
         after the last guide command",
        before.max_speed()
    );
    assert!(before.max_speed() > 0.1);
    assert!(stop_ms <= 200.0, "{stop_ms} ms");
    assert!(
        all.iter()
            .filter(|b| b.t_ns >= first_zero.t_ns)
            .all(|b| b.max_speed() == 0.0),
        "moved again after the stop"
    );
    stop.store(true, Ordering::SeqCst);
    publisher.await.unwrap();
    base.trigger.trigger();
    base.task.await.unwrap();
}

/// The velocity each wheel command asks of its contact point (from the robot description:
/// contact = steering axis + offset along the wheel's left normal), in `{B}`.
fn contact_velocities(cmds: &[WheelCommand; 4]) -> Vec<([f64; 2], [f64; 2])> {
    let robot = RobotDescription::irl1();
    cmds.iter()
        .zip(&robot.base.wheels)
        .map(|(c, w)| {
            let (s, co) = c.steer_rad.sin_cos();
            let p = [
                w.steer_axis_xy_m[0] - s * w.contact_offset_m,
                w.steer_axis_xy_m[1] + co * w.contact_offset_m,
            ];
            (p, [c.drive_mps * co, c.drive_mps * s])
        })
        .collect()
}

/// The spin gesture through the guide and base nodes: the left arm raised above the spin
/// threshold with its pan joint deflected by a push, the right arm at rest. The guide
/// commands a pure rotation from the pan torque; the base turns it into wheel commands whose
/// contact-point velocities are those of the rigid body turning about its centre, in the
/// direction of the pan torque, with no translation.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_raised_arm_pushed_sideways_turns_the_base_on_the_spot() {
    let clock = Arc::new(WallClock::new());
    let hub_port = free_loopback_port().unwrap();
    let base_port = free_loopback_port().unwrap();
    let guide_port = free_loopback_port().unwrap();
    let hub = node_session(hub_port, &[]).await;
    let cmds = cmd_watch(&hub, clock.clone()).await;
    let wrenches = wrench_watch(&hub).await;
    let (base, batches) = start_base(base_port, &[hub_port], clock.clone()).await;
    let guide = start_guide(guide_port, &[hub_port, base_port], clock.clone()).await;
    let robot = RobotDescription::irl1();
    let raised = 1.3;
    assert!(raised > robot.guidance.spin_tilt_threshold_rad);
    let rest: Vec<f64> = robot
        .arms
        .right
        .joints
        .iter()
        .map(|j| j.impedance.neutral_rad)
        .collect();
    // Ground truth: the raised arm in static equilibrium under a 10 N push to the right, and
    // the push around the pan axis that this is (rigid-body kinematics of that pose).
    let (raised_q, applied) = pose_under_pull(
        robot.arms.get(ArmSide::Left),
        robot.gravity_mps2,
        raised,
        Vector3::new(0.0, -10.0, 0.0),
    )
    .unwrap();
    let model = ArmModel::new(robot.arms.get(ArmSide::Left), robot.gravity_mps2).unwrap();
    let fk = model.forward(&raised_q).unwrap();
    let pan = model.joint_index(JointRole::Pan).unwrap();
    let r = fk.hand_position_m() - fk.joint_origin_m(pan);
    let lever_m = r.x.hypot(r.y);
    let push_n = (r.x * applied.y - r.y * applied.x) / lever_m;
    let want_radps = robot.guidance.spin_gain_radps_per_n * push_n;
    let poses: Poses = Arc::new(Mutex::new([Some(raised_q), Some(rest)]));
    let stop = Arc::new(AtomicBool::new(false));
    let publisher = arm_publisher(hub.clone(), clock.clone(), poses, stop.clone());
    wait_until("base turning", Duration::from_secs(10), || {
        batches
            .lock()
            .unwrap()
            .last()
            .is_some_and(|b| b.max_speed() > 0.01)
    })
    .await;
    // Let the wheels steer to their tangential headings.
    tokio::time::sleep(Duration::from_millis(2500)).await;

    let cmd = cmds.lock().unwrap().last().unwrap().1.clone();
    let pan_torque = wrenches
        .lock()
        .unwrap()
        .iter()
        .rev()
        .find(|w| w.side == ArmSide::Left)
        .unwrap()
        .pan_torque_nm;
    println!("spin: pan torque {pan_torque:.3} N·m → guide command {cmd:?}");
    assert_eq!((cmd.x_mps, cmd.y_mps), (0.0, 0.0));
    assert!(cmd.yaw_radps.abs() > 0.01, "{cmd:?}");
    assert_eq!(cmd.yaw_radps.signum(), pan_torque.signum());
    // At the spin gain times the push around the pan axis, whatever the raised arm's short
    // lever (measured: the lever, the push and the rate are printed).
    println!(
        "spin: lever {lever_m:.3} m, push {push_n:.2} N around the pan axis, want {want_radps:.3} rad/s"
    );
    assert!(
        (cmd.yaw_radps - want_radps).abs() < 0.05 * want_radps.abs(),
        "{cmd:?} against {want_radps} rad/s"
    );
    let batch = *batches.lock().unwrap().last().unwrap();
    let w = cmd.yaw_radps;
    for (p, v) in contact_velocities(&batch.cmds) {
        let rigid = [-w * p[1], w * p[0]];
        // The wheel frames carry the speed to 1 mm/s.
        assert!(
            (v[0] - rigid[0]).abs() < 2e-3 && (v[1] - rigid[1]).abs() < 2e-3,
            "contact {p:?} moves {v:?}; turning on the spot at {w} rad/s asks {rigid:?}"
        );
    }
    stop.store(true, Ordering::SeqCst);
    publisher.await.unwrap();
    guide.trigger.trigger();
    guide.task.await.unwrap();
    base.trigger.trigger();
    base.task.await.unwrap();
}

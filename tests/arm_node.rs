//! The arm node over a real Zenoh session with a loopback CAN bus whose other end plays the
//! eight joint modules (feedback at 200 Hz, heartbeats at 10 Hz): rates, torques and
//! gains, joint states, and the safe state when the feedback stops.

#![allow(clippy::unwrap_used)]

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use handguide::arm::{ArmNodeConfig, run_arm_node};
use handguide::can_backend::{CanEvent, LoopbackBackend};
use handguide::clock::{Clock, WallClock};
use handguide::runtime::{NodeContext, shutdown_pair};
use handguide::zenoh_config::{free_loopback_port, loopback_config};
use handguide_protocol::can::{
    AnyFrame, DeviceFrame, DeviceStatus, Heartbeat, JointCommand, JointFeedback, JointGains,
    NodeId, NodeState, decode_any,
};
use handguide_protocol::codec;
use handguide_protocol::keys::KeySpace;
use handguide_protocol::msg::diag::names;
use handguide_protocol::msg::{ArmSide, Diagnostics, JointState};

fn keys() -> KeySpace {
    KeySpace::new("hgarm").unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn arm_node_runs_the_impedance_loop_and_goes_safe_when_feedback_stops() {
    let clock = Arc::new(WallClock::new());
    let port = free_loopback_port().unwrap();
    let hub = zenoh::open(loopback_config(Some(port), &[]).unwrap())
        .await
        .unwrap();
    let session = zenoh::open(loopback_config(None, &[port]).unwrap())
        .await
        .unwrap();

    // Observers: joint states and diagnostics.
    let states = Arc::new(Mutex::new(Vec::<(u64, JointState)>::new()));
    let sub = hub
        .declare_subscriber(format!("{}/torso/arm/*/joint_state", keys().namespace()))
        .await
        .unwrap();
    let (s, c) = (states.clone(), clock.clone());
    tokio::spawn(async move {
        while let Ok(x) = sub.recv_async().await {
            if let Ok(js) = codec::decode::<JointState>(&x.payload().to_bytes()) {
                s.lock().unwrap().push((c.now_ns(), js));
            }
        }
    });
    let diag = Arc::new(Mutex::new(None::<Diagnostics>));
    let dsub = hub
        .declare_subscriber(keys().diag(&handguide_protocol::NodeName::new("arm").unwrap()))
        .await
        .unwrap();
    let d = diag.clone();
    tokio::spawn(async move {
        while let Ok(x) = dsub.recv_async().await {
            if let Ok(m) = codec::decode::<Diagnostics>(&x.payload().to_bytes()) {
                *d.lock().unwrap() = Some(m);
            }
        }
    });

    // The joint modules: left pan pushed to 0.1 rad, everything else at rest.
    let (can, mut peer) = LoopbackBackend::pair();
    let feeding = Arc::new(AtomicBool::new(true));
    let to_node = peer.to_node.clone();
    let f = feeding.clone();
    let devices = tokio::spawn(async move {
        let home = [0.0, -0.45, 0.0, 0.9];
        let mut tick = tokio::time::interval(Duration::from_millis(5));
        let mut k = 0u32;
        while f.load(Ordering::SeqCst) {
            tick.tick().await;
            for n in 1..=8u8 {
                let node = NodeId::new(n).unwrap();
                let mut q = home[usize::from((n - 1) % 4)];
                if n == 1 {
                    q = 0.1;
                }
                let fb = JointFeedback {
                    position_rad: q,
                    velocity_radps: 0.0,
                    torque_nm: 0.0,
                    status: DeviceStatus {
                        enabled: k > 2,
                        ..DeviceStatus::default()
                    },
                };
                let _ = to_node.send(CanEvent::Frame(fb.encode(node).unwrap()));
                if k.is_multiple_of(20) {
                    let hb = Heartbeat {
                        state: NodeState::Operational,
                        counter: (k / 20) as u8,
                        ..Heartbeat::default()
                    };
                    let _ = to_node.send(CanEvent::Frame(hb.encode(node).unwrap()));
                }
            }
            k += 1;
        }
    });
    let commands = Arc::new(Mutex::new(Vec::<(u64, u8, JointCommand)>::new()));
    let gains = Arc::new(Mutex::new(Vec::<(u64, u8, JointGains)>::new()));
    let (cm, gn, c) = (commands.clone(), gains.clone(), clock.clone());
    tokio::spawn(async move {
        while let Some(f) = peer.from_node.recv().await {
            match decode_any(&f) {
                Ok(AnyFrame::JointCommand(n, cmd)) => {
                    cm.lock().unwrap().push((c.now_ns(), n.get(), cmd));
                }
                Ok(AnyFrame::JointGains(n, g)) => {
                    gn.lock().unwrap().push((c.now_ns(), n.get(), g));
                }
                _ => {}
            }
        }
    });

    let config = ArmNodeConfig {
        namespace: keys().namespace().to_owned(),
        diag_period_ms: 500,
        ..ArmNodeConfig::default()
    };
    let (trigger, shutdown) = shutdown_pair();
    let ctx = NodeContext {
        clock: clock.clone(),
        shutdown,
    };
    let s = session.clone();
    let task = tokio::spawn(async move { run_arm_node(config, s, can, ctx).await.unwrap() });

    tokio::time::sleep(Duration::from_millis(500)).await;
    let t0 = clock.now_ns();
    tokio::time::sleep(Duration::from_millis(1000)).await;
    let t1 = clock.now_ns();
    let window = |v: &[(u64, u8, JointCommand)]| -> Vec<(u64, u8, JointCommand)> {
        v.iter()
            .filter(|(t, _, _)| *t > t0 && *t <= t1)
            .copied()
            .collect()
    };
    let cmds = window(&commands.lock().unwrap());
    let js: Vec<JointState> = states
        .lock()
        .unwrap()
        .iter()
        .filter(|(t, _)| *t > t0 && *t <= t1)
        .map(|(_, j)| j.clone())
        .collect();
    let left = js.iter().filter(|j| j.side == ArmSide::Left).count();
    let right = js.len() - left;
    let pan: Vec<&JointCommand> = cmds
        .iter()
        .filter(|(_, n, _)| *n == 1)
        .map(|(_, _, c)| c)
        .collect();
    let d = diag.lock().unwrap().clone().unwrap();
    let rate = d.gauge(names::LOOP_RATE_HZ).unwrap();
    let missed = d.counter(names::LOOP_MISSED_PERIODS).unwrap_or(0);
    println!(
        "arm node over 1 s: loop {rate:.0} Hz ({missed} missed periods since start), {} joint \
         commands ({} per joint), joint states left {left} right {right}",
        cmds.len(),
        pan.len()
    );
    assert!(rate > 800.0, "loop rate {rate}");
    // Bus load over the last diagnostics window against the traffic this test put on the
    // loopback bus and took off it: 8 joint feedbacks every 5 ms one way, the node's joint
    // commands (counted above, per second) the other; heartbeats and gains add ~2 %.
    let load = d.gauge(names::CAN_BUS_LOAD).unwrap();
    let fb_bits = f64::from(handguide_protocol::can::timing::frame_bits(
        &JointFeedback::default()
            .encode(NodeId::new(1).unwrap())
            .unwrap(),
    ));
    let cmd_bits = f64::from(handguide_protocol::can::timing::frame_bits(
        &JointCommand::default()
            .encode(NodeId::new(1).unwrap())
            .unwrap(),
    ));
    let expected = (8.0 * 200.0 * fb_bits + cmds.len() as f64 * cmd_bits) / 1e6;
    println!(
        "CAN bus load {:.1} % (expected ≈ {:.1} %)",
        load * 100.0,
        expected * 100.0
    );
    assert!(
        (0.8 * expected..=1.25 * expected).contains(&load),
        "bus load {load} vs {expected}"
    );
    assert!((150..=210).contains(&pan.len()), "{} exchanges", pan.len());
    // The modules close the spring and damper (the default `impedance_loop`): the pan is
    // sent its gravity compensation, 0 N·m at home, and its gains, 10 N·m/rad about 0 rad
    // and 0.6 N·m·s/rad, ten times a second; the module's law then answers the 0.1 rad
    // push with −1 N·m.
    let pan_gains: Vec<JointGains> = gains
        .lock()
        .unwrap()
        .iter()
        .filter(|(t, n, _)| *t > t0 && *t <= t1 && *n == 1)
        .map(|(_, _, g)| *g)
        .collect();
    assert!((9..=11).contains(&pan_gains.len()), "{pan_gains:?}");
    for c in &pan {
        let g = pan_gains[0];
        let module = c.torque_nm + g.stiffness_nm_per_rad * (g.reference_rad - 0.1);
        assert!(c.enable && c.torque_nm.abs() < 2e-3, "{c:?}");
        assert!((module + 1.0).abs() < 2e-3, "{c:?} {g:?}");
    }
    assert!(
        pan_gains
            .iter()
            .all(|g| (g.damping_nms_per_rad - 0.6).abs() < 1e-9)
    );
    assert!(
        (150..=210).contains(&left) && (150..=210).contains(&right),
        "{left} {right}"
    );
    assert!(js.iter().all(|j| j.position_rad.len() == 4));

    // The modules go quiet: within the 20 ms feedback timeout (+ one exchange) the arm is
    // commanded to its safe state and no joint state follows.
    feeding.store(false, Ordering::SeqCst);
    devices.await.unwrap();
    let t_quiet = clock.now_ns();
    tokio::time::sleep(Duration::from_millis(200)).await;
    let after: Vec<(u64, u8, JointCommand)> = commands
        .lock()
        .unwrap()
        .iter()
        .filter(|(t, _, _)| *t > t_quiet)
        .copied()
        .collect();
    let first_safe = after.iter().find(|(_, _, c)| !c.enable).unwrap().0;
    let last_state = states.lock().unwrap().last().unwrap().0;
    let safe_ms = (first_safe - t_quiet) as f64 / 1e6;
    println!(
        "feedback stopped: safe state commanded +{safe_ms:.1} ms, last joint state +{:.1} ms",
        (last_state as f64 - t_quiet as f64) / 1e6
    );
    assert!(safe_ms <= 30.0, "{safe_ms}");
    assert!(last_state <= t_quiet + 10_000_000);
    assert!(
        after
            .iter()
            .filter(|(t, _, _)| *t > first_safe)
            .all(|(_, _, c)| !c.enable && c.torque_nm == 0.0)
    );

    trigger.trigger();
    let exit = task.await.unwrap();
    assert!(exit.ticks > 1000);
}

/// An arm node configured to exchange with its joints faster than the shared bus can carry
/// (worst case over 70 %) does not start: it says so before it touches the bus, naming the
/// rate that fits, and sends not one frame.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_arm_configured_over_the_bus_budget_refuses_to_start_and_sends_nothing() {
    let port = free_loopback_port().unwrap();
    let session = zenoh::open(loopback_config(Some(port), &[]).unwrap())
        .await
        .unwrap();
    let (can, mut peer) = LoopbackBackend::pair();
    let (_trigger, shutdown) = shutdown_pair();
    let config = ArmNodeConfig {
        namespace: keys().namespace().to_owned(),
        exchange_rate_hz: 500.0,
        ..ArmNodeConfig::default()
    };
    let ctx = NodeContext {
        clock: Arc::new(WallClock::new()),
        shutdown,
    };
    let Err(err) = run_arm_node(config, session.clone(), can, ctx).await else {
        panic!("a 500 Hz exchange (worst case 105.2 %) must refuse to start");
    };
    let err = err.to_string();
    println!("{err}");
    for want in ["exchange_rate_hz", "500 Hz", "105.2 %", "70 %", "290.5 Hz"] {
        assert!(err.contains(want), "{err:?} lacks {want:?}");
    }
    assert!(
        peer.from_node.try_recv().is_err(),
        "a frame reached the bus"
    );
    session.close().await.unwrap();
}

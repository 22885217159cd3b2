//! The monitor (`handguide monitor`, `handguide sim --save`) on real Zenoh sessions on
//! loopback, its recordings read back with rerun's own decoder: a run through the nodes is
//! recorded with the documented entity paths and as many rows as the rates call for; a
//! monitor joining a running embedded sim records the pose moving the way the scenario pushes
//! and the forces; liveliness gives joined/lost events; garbage is counted and shown, and the
//! monitor carries on; the events the messages carry are logged.
#![cfg(feature = "viz")]
#![allow(missing_docs, clippy::unwrap_used)]

use std::time::Duration;

use handguide::embedded::{
    EmbeddedExtras, EmbeddedOptions, run_embedded_recorded, run_embedded_with,
};
use handguide::io::Counters;
use handguide::monitor::{MonitorConfig, start_monitor};
use handguide::viz::{Sink, VizConfig, open_sink_on, paths};
use handguide::zenoh_config::{free_loopback_port, loopback_config};
use handguide_protocol::msg::diag::names;
use handguide_protocol::msg::{
    BaseState, EStop, EStopAction, Sided, SimClock, SimTruth, SteeringMode, WallSegment, WheelState,
};
use handguide_protocol::robot::ArmSide;
use handguide_protocol::{Header, NodeName, codec};
use handguide_sim::runner::Runner;
use handguide_sim::scenario::Scenario;

mod support;
use support::rrd::{get, read_rrd, temp_rrd};

fn max(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::NEG_INFINITY, f64::max)
}

/// (a) `handguide sim --save`: a scripted pull of 8 N forward on each gripper from 0.5 s to
/// 4.5 s, 5 s simulated, recorded through the nodes by the in-process monitor.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn sim_save_records_the_run_through_the_nodes() {
    let path = temp_rrd("monitor-sim-save");
    let run = run_embedded_recorded(
        EmbeddedOptions {
            scenario: "pull-both-forward".into(),
            seed: None,
            realtime: false,
            namespace: "hgmon1".into(),
            ..Default::default()
        },
        &path,
    )
    .await
    .unwrap();
    let s = &run.summary;
    let stats = run.monitor.clone().unwrap();
    eprintln!(
        "{:.2} s simulated in {:.2} s wall; monitor: {stats:?}",
        s.duration_s, run.wall_s
    );
    assert!(s.completed, "{}", s.to_text());
    let builtin = Runner::new(&Scenario::builtin("pull-both-forward").unwrap())
        .unwrap()
        .run();
    eprintln!("built-in runner: {}", builtin.to_text());
    assert!(stats.summary_seen && stats.sim_time_seen, "{stats:?}");
    assert!(stats.undecodable.is_empty(), "{stats:?}");
    let e = read_rrd(&path);
    for (name, x) in &e {
        eprintln!(
            "  {name}: static {} temporal {} ({} sim_time values)",
            x.static_rows,
            x.temporal_rows,
            x.sim_times.len()
        );
    }

    // Static: view coordinates and the robot model, from the scenario.
    for p in [paths::WORLD, paths::BASE, paths::BODY] {
        let x = get(&e, p);
        assert!(x.static_rows >= 1 && x.temporal_rows == 0, "{p}: {x:?}");
    }

    // The base pose comes from the simulator's truth (100 Hz: every 10th 1 ms step), logged
    // on the 50 Hz grid of VizConfig::default(): one pose per 20 ms of sim_time.
    let rate_hz = VizConfig::default().snapshot_rate_hz;
    let expected = s.duration_s * rate_hz;
    let robot = get(&e, paths::ROBOT);
    assert!(robot.has("Transform3D"), "{:?}", robot.components);
    let n = robot.sim_times.len() as f64;
    assert!(
        n >= 0.9 * expected && n <= expected + 2.0,
        "{n} base poses for {expected} expected"
    );
    // Live data carries wall time too.
    assert!(robot.timelines.contains(paths::LOG_TIME), "{robot:?}");
    let poses = robot.translations_by_sim_time();
    let (t0, first) = poses[0];
    let (t1, last) = *poses.last().unwrap();
    assert!((t1 - t0) as f64 * 1e-9 > s.duration_s - 0.1);
    // Straight ahead from the origin: x grows (never back), y stays put, and the last pose
    // logged (at most 20 ms before the end, at ≤ 0.14 m/s) is where the simulator ended.
    assert!(first[0].abs() < 1e-3, "{first:?}");
    assert!(poses.windows(2).all(|w| w[1].1[0] >= w[0].1[0] - 1e-4));
    assert!(
        (f64::from(last[0]) - s.final_pose.x_m).abs() < 0.01,
        "{last:?} vs {:?}",
        s.final_pose
    );
    assert!(last[1].abs() < 0.01, "{last:?}");
    assert!(get(&e, paths::TRAIL).has("LineStrips3D"));

    // Wheels (measured and commanded), arms, forces at the 50 Hz grid of their own streams
    // (base state 100 Hz, joint states and wrenches 100 Hz or more).
    let most = 0.8 * expected;
    for p in [
        paths::wheel("front_left"),
        paths::wheel_drive("rear_right"),
        paths::wheel_drive_cmd("front_right"),
        paths::arm_links(ArmSide::Left),
        paths::gripper(ArmSide::Right),
        paths::force_estimated(ArmSide::Left),
        paths::force(ArmSide::Right, "f_a"),
        paths::force(ArmSide::Left, "f_s"),
        paths::TWIST_EXECUTED.to_string(),
        paths::TWIST_ACTUAL.to_string(),
        paths::twist("guide"),
    ] {
        let x = get(&e, &p);
        assert!(
            x.sim_times.len() as f64 >= most,
            "{p}: {}",
            x.sim_times.len()
        );
    }
    // The applied force (truth) while the script pulls: 4 s of 5.
    for side in ArmSide::BOTH {
        let x = get(&e, &paths::force_applied(side));
        assert!(x.has("Arrows3D"));
        let n = x.sim_times.len() as f64;
        assert!(
            n >= 0.9 * 4.0 * rate_hz && n <= 4.2 * rate_hz + 2.0,
            "{side}: {n}"
        );
        // |f| = 8 N while held, 0 otherwise.
        let f = &get(&e, &paths::plot_force_applied(side)).scalars;
        assert!((max(f) - 8.0).abs() < 1e-6, "{side}: {}", max(f));
        // The guide node's estimate of the same pull peaks where the built-in runner's
        // estimator (same model, no Zenoh) does; logged at 50 Hz, it may miss the very peak.
        let est = &get(&e, &paths::plot_force_estimated(side)).scalars;
        let reference = builtin.peak_estimated_force_n;
        assert!(
            (max(est) - reference).abs() < 0.1 * reference,
            "{side}: {} vs {reference} (built-in runner)",
            max(est)
        );
    }
    // The guide commands forward; the measured speed peaks where the simulator says.
    let guide_x = &get(&e, &paths::plot_velocity("x", "guide")).scalars;
    assert!(max(guide_x) > 0.05, "{}", max(guide_x));
    let actual_x = &get(&e, &paths::plot_velocity("x", "actual")).scalars;
    assert!(
        (max(actual_x) - s.peak_speed_mps).abs() < 0.02,
        "{} vs {}",
        max(actual_x),
        s.peak_speed_mps
    );
    for p in [
        paths::PLOT_STEERING_STATE,
        paths::PLOT_REORIENTATION_STOPS,
        paths::PLOT_ESTOP_LATCHED,
    ] {
        assert!(get(&e, p).sim_times.len() as f64 >= most, "{p}");
    }

    // Events: run start, every node joined, run end; the summary document.
    let events_entity = get(&e, paths::EVENTS);
    let events = events_entity.texts_in_time_order();
    eprintln!("events: {events:#?}");
    assert!(events[0].starts_with("run start"), "{events:?}");
    // Every event is on the sim_time timeline (0 before the first clock).
    assert_eq!(
        events_entity
            .timed_texts
            .iter()
            .filter(|r| r.1.is_none())
            .count(),
        0
    );
    for node in ["sim", "arm", "guide", "base"] {
        assert!(
            events.contains(&format!("node joined: {node}").as_str()),
            "{node}: {events:?}"
        );
    }
    assert!(events.iter().any(|t| t.starts_with("run end")));
    assert!(
        get(&e, paths::SUMMARY)
            .texts
            .iter()
            .any(|t| t.contains("pull-both-forward"))
    );
    let _ = std::fs::remove_file(&path);
}

/// (b) A monitor joining a running embedded sim from outside (the simulator's session listens
/// on one more endpoint; gossip connects the monitor to the other nodes) for a few seconds.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_monitor_records_a_running_sim() {
    let ns = "hgmon2";
    let port = free_loopback_port().unwrap();
    let extras = EmbeddedExtras {
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        ..EmbeddedExtras::default()
    };
    let sim = tokio::spawn(async move {
        run_embedded_with(
            EmbeddedOptions {
                scenario: "pull-both-forward".into(),
                seed: None,
                realtime: false,
                namespace: ns.into(),
                ..Default::default()
            },
            &extras,
        )
        .await
    });
    tokio::time::sleep(Duration::from_millis(300)).await;
    let session = zenoh::open(loopback_config(None, &[port]).unwrap())
        .await
        .unwrap();
    let path = temp_rrd("monitor-live");
    let rec = open_sink_on(&Sink::Save(path.clone()), "live", paths::LOG_TIME).unwrap();
    let monitor = start_monitor(&session, MonitorConfig::new(ns), rec)
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_secs(10)).await;
    let stats = monitor.stop().await.unwrap();
    session.close().await.unwrap();
    eprintln!("monitor: {stats:?}");
    let run = sim.await.unwrap().unwrap();
    assert!(run.summary.completed);
    assert!(stats.sim_time_seen, "{stats:?}");
    for node in ["sim", "arm", "guide", "base"] {
        assert!(stats.nodes_seen.contains(node), "{node}: {stats:?}");
    }

    let e = read_rrd(&path);
    let robot = get(&e, paths::ROBOT);
    let poses = robot.translations_by_sim_time();
    let span_s = (poses.last().unwrap().0 - poses[0].0) as f64 * 1e-9;
    eprintln!(
        "{} poses over {span_s:.2} s of sim_time, x {:?} → {:?}",
        poses.len(),
        poses[0].1,
        poses.last().unwrap().1
    );
    // One pose per 20 ms of the simulated time the monitor saw.
    let expected = span_s * VizConfig::default().snapshot_rate_hz;
    assert!(span_s > 0.5, "{span_s}");
    assert!(
        poses.len() as f64 >= 0.9 * expected && poses.len() as f64 <= expected + 2.0,
        "{} poses for {expected}",
        poses.len()
    );
    // The pull moves the robot forward, not sideways.
    let dx = f64::from(poses.last().unwrap().1[0] - poses[0].1[0]);
    let dy = f64::from(poses.last().unwrap().1[1] - poses[0].1[1]);
    assert!(dx > 0.02 && dy.abs() < 0.2 * dx, "dx {dx} dy {dy}");
    assert!(poses.windows(2).all(|w| w[1].1[0] >= w[0].1[0] - 1e-4));
    // Forces: the estimate at both grippers, the applied force from the truth.
    for side in ArmSide::BOTH {
        let est = get(&e, &paths::force_estimated(side));
        assert!(est.sim_times.len() as f64 >= 0.5 * expected, "{side}");
        let applied = &get(&e, &paths::plot_force_applied(side)).scalars;
        assert!(
            (max(applied) - 8.0).abs() < 1e-6,
            "{side}: {}",
            max(applied)
        );
    }
    let _ = std::fs::remove_file(&path);
}

/// A monitor on its own loopback session and a peer session connected to it.
async fn monitor_and_peer(
    ns: &str,
    name: &str,
) -> (
    zenoh::Session,
    zenoh::Session,
    handguide::monitor::RunningMonitor,
    std::path::PathBuf,
) {
    let port = free_loopback_port().unwrap();
    let mon_session = zenoh::open(loopback_config(Some(port), &[]).unwrap())
        .await
        .unwrap();
    let peer = zenoh::open(loopback_config(None, &[port]).unwrap())
        .await
        .unwrap();
    let path = temp_rrd(name);
    let rec = open_sink_on(&Sink::Save(path.clone()), name, paths::LOG_TIME).unwrap();
    let monitor = start_monitor(&mon_session, MonitorConfig::new(ns), rec)
        .await
        .unwrap();
    // Let the subscriptions reach the peer.
    tokio::time::sleep(Duration::from_millis(500)).await;
    (mon_session, peer, monitor, path)
}

/// (c) A node appearing and disappearing (its liveliness token) gives joined and lost events.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn liveliness_gives_joined_and_lost_events() {
    let ns = "hgmon3";
    let (mon_session, peer, monitor, path) = monitor_and_peer(ns, "monitor-alive").await;
    let token = peer
        .liveliness()
        .declare_token(format!("{ns}/alive/teleop"))
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    token.undeclare().await.unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;
    // Another namespace's node is not this robot's.
    let other = peer
        .liveliness()
        .declare_token("hgmon3x/alive/base")
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let stats = monitor.stop().await.unwrap();
    other.undeclare().await.unwrap();
    peer.close().await.unwrap();
    mon_session.close().await.unwrap();
    eprintln!("{stats:?}");
    assert_eq!(stats.nodes_seen.iter().collect::<Vec<_>>(), ["teleop"]);
    assert!(stats.nodes_lost.contains("teleop") && stats.nodes_alive.is_empty());

    let e = read_rrd(&path);
    let events = get(&e, paths::EVENTS).texts_in_time_order();
    eprintln!("{events:?}");
    let joined = events.iter().position(|t| *t == "node joined: teleop");
    let lost = events.iter().position(|t| *t == "node lost: teleop");
    assert!(
        matches!((joined, lost), (Some(j), Some(l)) if j < l),
        "{events:?}"
    );
    assert_eq!(
        get(&e, paths::PLOT_NODES_ALIVE).scalars,
        [1.0, 0.0],
        "nodes alive"
    );
    let _ = std::fs::remove_file(&path);
}

fn base_state(x_m: f64) -> BaseState {
    let wheel = WheelState {
        steer_rad: 0.0,
        speed_mps: 0.1,
        steer_cmd_rad: 0.0,
        speed_cmd_mps: 0.1,
    };
    BaseState {
        header: Header::new(NodeName::new("base").unwrap(), 1, 1_000),
        pose: handguide_protocol::msg::Pose2 {
            x_m,
            y_m: 0.0,
            yaw_rad: 0.0,
        },
        twist: Default::default(),
        wheels: [wheel; 4].into_iter().collect(),
        mode: SteeringMode::Driving,
        reorientation_count: 0,
        active_source: None,
        estop_latched: false,
        odometry: None,
        wheel_fault: None,
    }
}

/// (d) Garbage on a key the monitor decodes: counted per key, plotted, a warning event; the
/// monitor goes on and shows the valid message that follows.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn garbage_is_counted_and_shown_and_the_monitor_goes_on() {
    let ns = "hgmon4";
    let (mon_session, peer, monitor, path) = monitor_and_peer(ns, "monitor-garbage").await;
    let key = format!("{ns}/base/state");
    let garbage: [&[u8]; 3] = [b"\xff\x00garbage", b"", &[0xa1, 0x61, 0x78, 0xf9]];
    for g in garbage {
        peer.put(&key, g.to_vec()).await.unwrap();
    }
    // A well-formed message with a non-finite value is refused as well (validation).
    let mut bad = codec::encode(&base_state(0.125)).unwrap();
    let needle = 0.125f64.to_be_bytes();
    let at = bad.windows(8).position(|w| w == needle).unwrap();
    bad[at..at + 8].copy_from_slice(&f64::NAN.to_be_bytes());
    peer.put(&key, bad).await.unwrap();
    peer.put(format!("{ns}/estop"), b"not an estop".to_vec())
        .await
        .unwrap();
    peer.put(&key, codec::encode(&base_state(1.5)).unwrap())
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(700)).await;
    let stats = monitor.stop().await.unwrap();
    peer.close().await.unwrap();
    mon_session.close().await.unwrap();
    eprintln!("{stats:?}");
    assert_eq!(stats.undecodable.get("base/state"), Some(&4), "{stats:?}");
    assert_eq!(stats.undecodable.get("estop"), Some(&1), "{stats:?}");
    assert_eq!(stats.accepted.get("base_state"), Some(&1), "{stats:?}");
    assert_eq!(stats.rejections.get("rx.invalid"), 1, "{stats:?}");

    let e = read_rrd(&path);
    assert_eq!(
        get(&e, &paths::plot_undecodable("base/state")).scalars,
        [1.0, 2.0, 3.0, 4.0]
    );
    let events = get(&e, paths::EVENTS).texts_in_time_order();
    eprintln!("{events:?}");
    // One warning per key per second, each counted.
    let warnings: Vec<&str> = events
        .iter()
        .copied()
        .filter(|t| t.starts_with("undecodable"))
        .collect();
    assert_eq!(warnings.len(), 2, "{events:?}");
    assert!(warnings[0].starts_with("undecodable base_state on `base/state` (1 so far)"));
    assert!(warnings[1].starts_with("undecodable estop on `estop` (1 so far)"));
    // The valid message after the garbage is drawn.
    let poses = &get(&e, paths::ROBOT).translations;
    assert_eq!(poses.len(), 1, "{poses:?}");
    assert!((poses[0].1[0] - 1.5).abs() < 1e-6);
    let _ = std::fs::remove_file(&path);
}

fn truth(t_ns: u64, collision: bool) -> SimTruth {
    SimTruth {
        header: Header::new(NodeName::new("sim").unwrap(), t_ns / 10_000_000, t_ns),
        pose: handguide_protocol::msg::Pose2 {
            x_m: 0.5,
            y_m: 0.25,
            yaw_rad: 0.0,
        },
        twist: Default::default(),
        applied_force_base_n: Sided {
            left: Some([3.0, 4.0, 0.0]),
            right: None,
        },
        guide_xy_m: Some([1.5, 0.0]),
        min_clearance_m: if collision { 0.0 } else { 0.2 },
        collision,
        walls: vec![WallSegment {
            start_m: [-1.0, 1.0],
            end_m: [3.0, 1.0],
        }],
    }
}

/// The events the messages carry: steering transitions, the watchdog counter, an e-stop, a
/// collision in the truth, a simulator clock going back; and the walls from the truth.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn messages_give_the_documented_events() {
    let ns = "hgmon5";
    let (mon_session, peer, monitor, path) = monitor_and_peer(ns, "monitor-events").await;
    let put = |key: String, bytes: Vec<u8>| {
        let peer = peer.clone();
        async move { peer.put(key, bytes).await.unwrap() }
    };
    let clock = |t: u64| {
        codec::encode(&SimClock {
            header: Header::new(NodeName::new("sim").unwrap(), t, t),
            sim_time_ns: t,
        })
        .unwrap()
    };
    let diag = |trips: u64| {
        let mut c = Counters::default();
        c.add(names::WATCHDOG_TRIPS, trips);
        let mut d = c.to_diagnostics(1.0, &[(names::CAN_BUS_LOAD, 0.25)]);
        d.header = Header::new(NodeName::new("base").unwrap(), trips, 0);
        codec::encode(&d).unwrap()
    };
    let state = |mode: SteeringMode, count: u32| {
        let mut s = base_state(0.0);
        s.mode = mode;
        s.reorientation_count = count;
        codec::encode(&s).unwrap()
    };
    let ms = 1_000_000;
    put(format!("{ns}/sim/clock"), clock(2_000 * ms)).await;
    put(
        format!("{ns}/sim/truth"),
        codec::encode(&truth(2_000 * ms, false)).unwrap(),
    )
    .await;
    put(format!("{ns}/base/state"), state(SteeringMode::Driving, 0)).await;
    put(format!("{ns}/sim/clock"), clock(2_100 * ms)).await;
    put(
        format!("{ns}/base/state"),
        state(SteeringMode::Reorienting, 0),
    )
    .await;
    put(format!("{ns}/sim/clock"), clock(2_600 * ms)).await;
    put(format!("{ns}/base/state"), state(SteeringMode::Driving, 0)).await;
    put(format!("{ns}/diag/base"), diag(0)).await;
    put(format!("{ns}/diag/base"), diag(2)).await;
    put(
        format!("{ns}/sim/truth"),
        codec::encode(&truth(2_700 * ms, true)).unwrap(),
    )
    .await;
    put(format!("{ns}/sim/clock"), clock(2_950 * ms)).await;
    put(
        format!("{ns}/sim/truth"),
        codec::encode(&truth(2_950 * ms, false)).unwrap(),
    )
    .await;
    let estop = EStop {
        header: Header::new(NodeName::new("teleop").unwrap(), 0, 3_000 * ms),
        action: EStopAction::Engage,
        reason: "button".into(),
    };
    put(format!("{ns}/estop"), codec::encode(&estop).unwrap()).await;
    put(format!("{ns}/base/state"), state(SteeringMode::EStopped, 0)).await;
    put(format!("{ns}/sim/clock"), clock(10 * ms)).await;
    tokio::time::sleep(Duration::from_millis(700)).await;
    let stats = monitor.stop().await.unwrap();
    peer.close().await.unwrap();
    mon_session.close().await.unwrap();
    eprintln!("{stats:?}");
    assert!(stats.undecodable.is_empty(), "{stats:?}");

    let e = read_rrd(&path);
    let events = get(&e, paths::EVENTS).texts_in_time_order();
    eprintln!("{events:#?}");
    let expected = [
        "simulator clock heard: rows now carry sim_time",
        "command source: none",
        "reorientation start (from driving)",
        "reorientation end after 0.50 s, now driving",
        "watchdog stop: node `base` counts 2 watchdog trip(s) (2 new), base commanded zero",
        "collision onset: chassis touches a wall at (0.50, 0.25) m",
        "contact ended after 0.25 s",
        "e-stop: engage from `teleop`: button",
        "e-stop: steering controller latched the e-stop",
        "simulator clock went back from 2.950 s to 0.010 s: a new run",
    ];
    assert_eq!(events, expected);
    // The walls of the truth, static; the applied force at 5 N; the bus load gauge.
    assert_eq!(get(&e, paths::WALLS).static_rows, 1);
    assert_eq!(
        get(&e, &paths::plot_force_applied(ArmSide::Left)).scalars[0],
        5.0
    );
    assert_eq!(
        get(&e, &paths::plot_can_bus_load("base")).scalars,
        [0.25, 0.25]
    );
    assert_eq!(
        get(&e, &paths::plot_diag("base", names::WATCHDOG_TRIPS)).scalars,
        [0.0, 2.0]
    );
    assert!(get(&e, paths::GUIDE).has("Points3D"));
    let _ = std::fs::remove_file(&path);
}

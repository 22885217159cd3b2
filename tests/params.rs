//! Run-time parameters over real Zenoh on loopback: the guide node's `<ns>/param/guide`
//! queryable read and changed by a client session while the node runs, with its effect on
//! the published command; the base node's `<ns>/param/base` read, set and refused.

#![allow(clippy::unwrap_used)]

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use handguide::clock::{Clock, WallClock};
use handguide::guide::{GuideNodeConfig, run_guide_node};
use handguide::params::set_request;
use handguide::runtime::{NodeContext, shutdown_pair};
use handguide::zenoh_config::{free_loopback_port, loopback_config};
use handguide_cores::guide::statics::pose_under_pull;
use handguide_protocol::codec;
use handguide_protocol::keys::KeySpace;
use handguide_protocol::msg::{
    ArmSide, CmdSource, CmdVel, JointState, ParamReply, ParamValue, joint_values,
};
use handguide_protocol::robot::RobotDescription;
use handguide_protocol::{Header, NodeName};
use nalgebra::Vector3;

fn keys() -> KeySpace {
    KeySpace::new("hgparams").unwrap()
}

fn guide_name() -> NodeName {
    NodeName::new("guide").unwrap()
}

/// Gets `name` (or all parameters): every reply, decoded; `Err` for error replies.
async fn get(session: &zenoh::Session, name: Option<&str>) -> Vec<Result<ParamReply, String>> {
    get_from(session, &guide_name(), name).await
}

/// [`get`] from any node's parameters.
async fn get_from(
    session: &zenoh::Session,
    node: &NodeName,
    name: Option<&str>,
) -> Vec<Result<ParamReply, String>> {
    let replies = session
        .get(keys().param_get_selector(node, name))
        // Every reply comes on the same key: the default consolidation would keep one.
        .consolidation(zenoh::query::ConsolidationMode::None)
        .timeout(Duration::from_secs(2))
        .await
        .unwrap();
    collect(replies).await
}

async fn collect(
    replies: zenoh::handlers::FifoChannelHandler<zenoh::query::Reply>,
) -> Vec<Result<ParamReply, String>> {
    let mut out = Vec::new();
    while let Ok(r) = replies.recv_async().await {
        out.push(match r.result() {
            Ok(s) => Ok(codec::decode::<ParamReply>(&s.payload().to_bytes()).unwrap()),
            Err(e) => Err(e.payload().try_to_string().unwrap().into_owned()),
        });
    }
    out
}

async fn set(
    session: &zenoh::Session,
    clock: &WallClock,
    seq: u64,
    name: &str,
    value: ParamValue,
) -> ParamReply {
    set_on(session, &guide_name(), clock, seq, name, value).await
}

/// [`set`] on any node's parameters.
async fn set_on(
    session: &zenoh::Session,
    node: &NodeName,
    clock: &WallClock,
    seq: u64,
    name: &str,
    value: ParamValue,
) -> ParamReply {
    set_raw_on(
        session,
        node,
        codec::encode(&set_request(
            NodeName::new("tuner").unwrap(),
            seq,
            clock.now_ns(),
            name,
            value,
        ))
        .unwrap(),
    )
    .await
    .pop()
    .unwrap()
    .unwrap()
}

async fn set_raw(session: &zenoh::Session, payload: Vec<u8>) -> Vec<Result<ParamReply, String>> {
    set_raw_on(session, &guide_name(), payload).await
}

async fn set_raw_on(
    session: &zenoh::Session,
    node: &NodeName,
    payload: Vec<u8>,
) -> Vec<Result<ParamReply, String>> {
    let replies = session
        .get(keys().param(node))
        .payload(payload)
        .timeout(Duration::from_secs(2))
        .await
        .unwrap();
    collect(replies).await
}

/// The mean forward command over the last `window` of received commands.
fn mean_x(log: &Mutex<Vec<(u64, f64)>>, since_ns: u64) -> f64 {
    let l = log.lock().unwrap();
    let xs: Vec<f64> = l
        .iter()
        .filter(|(t, _)| *t > since_ns)
        .map(|(_, x)| *x)
        .collect();
    assert!(xs.len() > 5, "too few commands");
    xs.iter().sum::<f64>() / xs.len() as f64
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn guide_parameters_are_read_and_set_live() {
    let clock = Arc::new(WallClock::new());
    let (hub_port, guide_port) = (free_loopback_port().unwrap(), free_loopback_port().unwrap());
    let hub = zenoh::open(loopback_config(Some(hub_port), &[]).unwrap())
        .await
        .unwrap();
    let guide_session = zenoh::open(loopback_config(Some(guide_port), &[hub_port]).unwrap())
        .await
        .unwrap();
    let (trigger, shutdown) = shutdown_pair();
    // The paper's condition from the config file's keys (Table II gains with the linear law,
    // the paper's estimator): its steady state follows a gain change within one step, so the
    // ratios below are exact.
    let config = GuideNodeConfig {
        namespace: keys().namespace().to_owned(),
        estimator_mode: "paper".into(),
        gain_set: "paper".into(),
        ..GuideNodeConfig::default()
    };
    let ctx = NodeContext {
        clock: clock.clone(),
        shutdown,
    };
    let gs = guide_session.clone();
    let task = tokio::spawn(async move { run_guide_node(config, gs, ctx).await.unwrap() });

    // The left arm pulled forward by 10 N, published at 200 Hz.
    let robot = RobotDescription::irl1();
    let (q, _) =
        pose_under_pull(&robot.arms.left, 9.81, -0.45, Vector3::new(10.0, 0.0, 0.0)).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let (s, c, st) = (hub.clone(), clock.clone(), stop.clone());
    let publisher = tokio::spawn(async move {
        let p = s
            .declare_publisher(keys().joint_state(ArmSide::Left))
            .await
            .unwrap();
        let mut seq = 0;
        while !st.load(Ordering::SeqCst) {
            let js = JointState {
                header: Header::new(NodeName::new("arm").unwrap(), seq, c.now_ns()),
                side: ArmSide::Left,
                position_rad: joint_values(&q).unwrap(),
                velocity_radps: joint_values(&[0.0; 4]).unwrap(),
                torque_nm: joint_values(&[0.0; 4]).unwrap(),
            };
            p.put(codec::encode(&js).unwrap()).await.unwrap();
            seq += 1;
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    });
    let log = Arc::new(Mutex::new(Vec::<(u64, f64)>::new()));
    let sub = hub
        .declare_subscriber(keys().cmd_vel(CmdSource::Guide))
        .await
        .unwrap();
    let (l, c) = (log.clone(), clock.clone());
    tokio::spawn(async move {
        while let Ok(s) = sub.recv_async().await {
            if let Ok(cmd) = codec::decode::<CmdVel>(&s.payload().to_bytes()) {
                l.lock().unwrap().push((c.now_ns(), cmd.x_mps));
            }
        }
    });

    // The queryable may take a moment to be routed: retry the first get.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(5);
    let k_f = "guidance.k_f_m_per_ns";
    let first = loop {
        let r = get(&hub, Some(k_f)).await;
        if !r.is_empty() {
            break r;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "no parameter replies"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    let reply = first[0].clone().unwrap();
    assert_eq!(
        (reply.name.as_str(), reply.value, reply.error),
        (k_f, Some(ParamValue::F64(0.03)), None)
    );

    tokio::time::sleep(Duration::from_millis(300)).await;
    let x_003 = mean_x(&log, clock.now_ns() - 200_000_000);

    // k_f 0.05: the command scales by 5/3.
    let t0 = std::time::Instant::now();
    let r = set(&hub, &clock, 0, k_f, ParamValue::F64(0.05)).await;
    let set_ms = t0.elapsed().as_secs_f64() * 1e3;
    assert_eq!((r.value, r.error), (Some(ParamValue::F64(0.05)), None));
    let t_set = clock.now_ns();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let x_005 = mean_x(&log, t_set + 20_000_000);
    println!(
        "k_f 0.03 → 0.05 (set round trip {set_ms:.1} ms): x {x_003:.4} → {x_005:.4} m/s, ratio {:.4}",
        x_005 / x_003
    );
    assert!(x_003 > 0.02, "{x_003}");
    assert!(
        (x_005 / x_003 - 5.0 / 3.0).abs() < 0.01,
        "{x_003} → {x_005}"
    );

    // Refused: negative gain (value unchanged), unknown name, wrong type.
    let r = set(&hub, &clock, 1, k_f, ParamValue::F64(-1.0)).await;
    println!("k_f = -1 refused: {:?}", r.error);
    assert_eq!(r.value, Some(ParamValue::F64(0.05)));
    assert!(r.error.is_some());
    let r = set(
        &hub,
        &clock,
        2,
        "guidance.warp_factor",
        ParamValue::F64(9.0),
    )
    .await;
    assert_eq!(r.value, None);
    assert!(r.error.unwrap().contains("unknown"));
    let r = set(&hub, &clock, 3, "estimator.mode", ParamValue::F64(1.0)).await;
    assert!(r.error.is_some());
    assert_eq!(r.value, Some(ParamValue::Text("paper".into())));
    assert_eq!(
        get(&hub, Some(k_f)).await[0].clone().unwrap().value,
        Some(ParamValue::F64(0.05))
    );
    let r = get(&hub, Some("guidance.nothing")).await[0]
        .clone()
        .unwrap();
    assert!(r.value.is_none() && r.error.is_some());

    // A replayed set (the same bytes again) is refused; garbage gets an error reply.
    let bytes = codec::encode(&set_request(
        NodeName::new("tuner").unwrap(),
        10,
        clock.now_ns(),
        "guidance.deadband_force_n",
        ParamValue::F64(2.0),
    ))
    .unwrap();
    assert!(set_raw(&hub, bytes.clone()).await[0].is_ok());
    let replay = set_raw(&hub, bytes).await;
    println!("replayed set: {:?}", replay[0]);
    assert!(replay[0].is_err());
    assert!(set_raw(&hub, vec![0xde, 0xad]).await[0].is_err());
    assert_eq!(
        get(&hub, Some(k_f)).await[0].clone().unwrap().value,
        Some(ParamValue::F64(0.05))
    );
    set(
        &hub,
        &clock,
        11,
        "guidance.deadband_force_n",
        ParamValue::F64(1.5),
    )
    .await;

    // Get all: one reply per parameter, all readable.
    let all = get(&hub, None).await;
    println!("guide parameters: {}", all.len());
    assert!(all.len() >= 20);
    assert!(
        all.iter()
            .all(|r| r.as_ref().is_ok_and(|r| r.value.is_some()))
    );

    // Estimator mode switch takes effect live.
    let r = set(
        &hub,
        &clock,
        12,
        "estimator.mode",
        ParamValue::Text("exact".into()),
    )
    .await;
    assert_eq!(r.error, None);
    let t_mode = clock.now_ns();
    tokio::time::sleep(Duration::from_millis(300)).await;
    let x_exact = mean_x(&log, t_mode + 20_000_000);
    println!("estimator exact: x {x_exact:.4} m/s (paper {x_005:.4})");
    assert!(
        x_exact > 1.5 * x_005,
        "exact mode should read the full pull"
    );

    stop.store(true, Ordering::SeqCst);
    publisher.await.unwrap();
    trigger.trigger();
    let exit = task.await.unwrap();
    let refused = exit
        .counters
        .iter()
        .find(|(n, _)| n == "param.refused")
        .map_or(0, |(_, v)| *v);
    assert!(refused >= 4, "{:?}", exit.counters);
}

/// The base's parameters over Zenoh: all listed, a limit lowered and read back, a watchdog
/// that would break the 200 ms stop bound refused (the value in force unchanged).
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn base_parameters_are_read_set_and_refused_live() {
    use handguide::base::{BaseNodeConfig, run_base_node};
    use handguide::can_backend::LoopbackBackend;
    let clock = Arc::new(WallClock::new());
    let (hub_port, base_port) = (free_loopback_port().unwrap(), free_loopback_port().unwrap());
    let hub = zenoh::open(loopback_config(Some(hub_port), &[]).unwrap())
        .await
        .unwrap();
    let base_session = zenoh::open(loopback_config(Some(base_port), &[hub_port]).unwrap())
        .await
        .unwrap();
    let (trigger, shutdown) = shutdown_pair();
    let config = BaseNodeConfig {
        namespace: keys().namespace().to_owned(),
        ..BaseNodeConfig::default()
    };
    let ctx = NodeContext {
        clock: clock.clone(),
        shutdown,
    };
    let (can, _peer) = LoopbackBackend::pair();
    let bs = base_session.clone();
    let task = tokio::spawn(async move { run_base_node(config, bs, can, ctx).await.unwrap() });
    let base = NodeName::new("base").unwrap();

    // The queryable is up once a get-all answers.
    let mut all = Vec::new();
    for _ in 0..50 {
        all = get_from(&hub, &base, None).await;
        if !all.is_empty() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let names: Vec<String> = all.iter().map(|r| r.clone().unwrap().name).collect();
    for n in [
        "limits.max_linear_mps",
        "watchdog_ms",
        "steering.hold_headings_at_zero_speed",
    ] {
        assert!(names.iter().any(|x| x == n), "{n} missing from {names:?}");
    }
    let r = set_on(
        &hub,
        &base,
        &clock,
        1,
        "limits.max_linear_mps",
        ParamValue::F64(0.25),
    )
    .await;
    assert_eq!((r.value, r.error), (Some(ParamValue::F64(0.25)), None));
    let r = set_on(
        &hub,
        &base,
        &clock,
        2,
        "watchdog_ms",
        ParamValue::F64(180.0),
    )
    .await;
    assert!(r.error.is_some(), "{r:?}");
    assert_eq!(r.value, Some(ParamValue::F64(100.0)));
    let back = get_from(&hub, &base, Some("limits.max_linear_mps")).await;
    assert_eq!(back[0].clone().unwrap().value, Some(ParamValue::F64(0.25)));

    trigger.trigger();
    task.await.unwrap();
    base_session.close().await.unwrap();
    hub.close().await.unwrap();
}

/// A guide node configured with a gain set its robot description lacks does not start: the
/// error names the key, the value and the sets there are.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_guide_with_an_unknown_gain_set_refuses_to_start() {
    let port = free_loopback_port().unwrap();
    let session = zenoh::open(loopback_config(Some(port), &[]).unwrap())
        .await
        .unwrap();
    let (_trigger, shutdown) = shutdown_pair();
    let config = GuideNodeConfig {
        namespace: keys().namespace().to_owned(),
        gain_set: "featherweight".into(),
        ..GuideNodeConfig::default()
    };
    let ctx = NodeContext {
        clock: Arc::new(WallClock::new()),
        shutdown,
    };
    let Err(err) = run_guide_node(config, session, ctx).await else {
        panic!("an unknown gain set must refuse to start");
    };
    let err = err.to_string();
    println!("{err}");
    for want in ["gain_set", "featherweight", "default", "paper"] {
        assert!(err.contains(want), "{err:?} lacks {want:?}");
    }
}

//! `handguide ros2` as a ROS 2 system on rmw_zenoh sees it (docs/ROS2.md): two Zenoh
//! sessions on loopback, the bridge on one, and on the other a "ROS 2 side" that knows only
//! what rmw_zenoh's design document and the published ROS 2 definitions say — the key
//! expressions and type hashes below are written out literally, not built with the
//! bridge's code — plus handguide messages put where the robot's nodes put them.

#![allow(clippy::unwrap_used)]

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use handguide::ros2::{Ros2NodeConfig, run_ros2_node};
use handguide::runtime::shutdown_pair;
use handguide::zenoh_config::{free_loopback_port, loopback_config};
use handguide_protocol::codec;
use handguide_protocol::msg::{
    ArmSide, ArmWrench, BaseState, CmdSource, CmdVel, EstimatorMode, JointState, Pose2,
    SteeringMode, Twist2, WheelState, joint_values,
};
use handguide_protocol::ros2::msgs::{
    JointState as RosJointState, Odometry, RosMessage, TfMessage, Twist, WrenchStamped,
};
use handguide_protocol::ros2::rmw::{Attachment, gid_of_token};
use handguide_protocol::{Header, NodeName};
use zenoh::Session;
use zenoh::sample::SampleKind;

const NS: &str = "rostest";
const ODOM: &str = "0/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0";
const TF: &str = "0/tf/tf2_msgs::msg::dds_::TFMessage_/RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087";
const LEFT_JOINTS: &str = "0/left_arm/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e";
const LEFT_WRENCH: &str = "0/left_arm/wrench/geometry_msgs::msg::dds_::WrenchStamped_/RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77";
const CMD_VEL: &str = "0/cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a";
const WAIT: Duration = Duration::from_secs(10);

fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

fn header(node: &str, seq: u64) -> Header {
    Header::new(NodeName::new(node).unwrap(), seq, now_ns())
}

/// The joint state both bridge tests send and decode (one arm, every field distinct).
fn sample_joint_state(side: ArmSide) -> JointState {
    JointState {
        header: header("arm", 1),
        side,
        position_rad: joint_values(&[0.1, -0.2, 0.3, 1.2]).unwrap(),
        velocity_radps: joint_values(&[0.0, 0.0, 0.0, 0.5]).unwrap(),
        torque_nm: joint_values(&[1.0, 2.0, 0.5, -0.25]).unwrap(),
    }
}

/// The left-gripper wrench both bridge tests send and decode.
fn sample_wrench() -> ArmWrench {
    ArmWrench {
        header: header("guide", 1),
        side: ArmSide::Left,
        force_base_n: [12.0, 3.0, 0.0],
        // (r_BH × f_H)_z for the hand below: 0.6·3 − 0.4·12.
        torque_base_z_nm: -3.0,
        f_a_base_n: [12.0, 3.0, 0.0],
        f_s_base_n: [0.0; 3],
        hand_in_base_m: [0.6, 0.4, 0.9],
        shoulder_tilt_rad: 0.0,
        pan_torque_nm: 0.0,
        mode: EstimatorMode::Exact,
        valid: true,
    }
}

async fn wait_for(mut cond: impl FnMut() -> bool) -> bool {
    let t0 = Instant::now();
    while !cond() {
        if t0.elapsed() > WAIT {
            return false;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    true
}

type Seen = Arc<Mutex<Vec<(Vec<u8>, Option<Vec<u8>>)>>>;

/// Liveliness samples under rmw_zenoh's graph prefix: (key, put or delete), in order.
type Graph = Arc<Mutex<Vec<(String, bool)>>>;

/// The ROS 2 graph as rmw_zenoh's discovery reads it: the liveliness tokens under
/// `@ros2_lv/<domain>/**`, those already declared included.
async fn ros2_graph_watch(ros: &Session) -> (Graph, zenoh::pubsub::Subscriber<()>) {
    ros2_graph_watch_in(ros, 0).await
}

/// [`ros2_graph_watch`] in ROS domain `domain`.
async fn ros2_graph_watch_in(ros: &Session, domain: u32) -> (Graph, zenoh::pubsub::Subscriber<()>) {
    let graph: Graph = Arc::default();
    let g = graph.clone();
    let sub = ros
        .liveliness()
        .declare_subscriber(format!("@ros2_lv/{domain}/**"))
        .history(true)
        .callback(move |s| {
            g.lock().unwrap().push((
                s.key_expr().as_str().to_owned(),
                s.kind() == SampleKind::Put,
            ));
        })
        .await
        .unwrap();
    (graph, sub)
}

async fn watch(ros: &Session, key: &str) -> (Seen, zenoh::pubsub::Subscriber<()>) {
    let seen: Seen = Arc::default();
    let s = seen.clone();
    let sub = ros
        .declare_subscriber(key.to_owned())
        .callback(move |sample| {
            s.lock().unwrap().push((
                sample.payload().to_bytes().to_vec(),
                sample.attachment().map(|a| a.to_bytes().to_vec()),
            ));
        })
        .await
        .unwrap();
    (seen, sub)
}

async fn pair() -> (Session, Session, u16) {
    let port = free_loopback_port().unwrap();
    let bridge = zenoh::open(loopback_config(Some(port), &[]).unwrap())
        .await
        .unwrap();
    let ros = zenoh::open(loopback_config(None, &[port]).unwrap())
        .await
        .unwrap();
    (bridge, ros, port)
}

fn tokens(ros_tokens: &Mutex<Vec<(String, bool)>>) -> Vec<String> {
    let mut live: Vec<String> = Vec::new();
    for (k, put) in ros_tokens.lock().unwrap().iter() {
        if *put {
            live.push(k.clone());
        } else {
            live.retain(|l| l != k);
        }
    }
    live
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_ros2_system_sees_the_robot_as_rmw_zenoh_nodes_publish_and_drives_it_as_nav() {
    let (bridge_session, ros, port) = pair().await;
    // The ROS 2 graph: rmw_zenoh's liveliness tokens under `@ros2_lv/<domain>/**`.
    let (graph, _graph_sub) = ros2_graph_watch(&ros).await;
    let (odom, _s1) = watch(&ros, ODOM).await;
    let (tf, _s2) = watch(&ros, TF).await;
    let (joints, _s3) = watch(&ros, LEFT_JOINTS).await;
    let (wrench, _s4) = watch(&ros, LEFT_WRENCH).await;
    let (nav, _s5) = watch(&ros, &format!("{NS}/cmd_vel/nav")).await;

    let (trigger, shutdown) = shutdown_pair();
    let config = Ros2NodeConfig {
        namespace: NS.into(),
        accept_cmd_vel: true,
        ..Ros2NodeConfig::default()
    };
    let bridge = tokio::spawn(run_ros2_node(config, bridge_session.clone(), shutdown));
    let zid = bridge_session.zid().to_string();
    assert!(
        wait_for(|| tokens(&graph).len() == 9).await,
        "graph: {:?}",
        tokens(&graph)
    );
    let live = tokens(&graph);
    // The node, as rmw_zenoh's design document writes a node in the root namespace.
    assert!(
        live.contains(&format!("@ros2_lv/0/{zid}/0/0/NN/%/%/handguide")),
        "{live:?}"
    );
    let odom_token = format!(
        "@ros2_lv/0/{zid}/0/1/MP/%/%/handguide/%odom/nav_msgs::msg::dds_::Odometry_/\
         RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0/::,10:,:,:,,"
    );
    assert!(live.contains(&odom_token), "{live:?}");
    assert!(live.iter().any(|t| {
        t.contains("/MS/%/%/handguide/%cmd_vel/geometry_msgs::msg::dds_::Twist_/RIHS01_9c45")
    }));
    for t in &live {
        let parts = t.split('/').count();
        assert!(parts == 9 || parts == 13, "{t}: {parts} chunks");
        assert!(t.split('/').all(|c| !c.is_empty()), "{t}");
    }

    // The robot's nodes publish; the ROS side receives CDR with rmw_zenoh's attachment.
    // The robot's side: a session of its own, as the nodes have.
    let hg = zenoh::open(loopback_config(None, &[port]).unwrap())
        .await
        .unwrap();
    let base_pub = hg
        .declare_publisher(format!("{NS}/base/state"))
        .await
        .unwrap();
    let js_pub = hg
        .declare_publisher(format!("{NS}/torso/arm/left/joint_state"))
        .await
        .unwrap();
    let w_pub = hg
        .declare_publisher(format!("{NS}/torso/arm/left/wrench"))
        .await
        .unwrap();
    let state = |seq: u64| BaseState {
        header: header("base", seq),
        pose: Pose2 {
            x_m: 1.25,
            y_m: -0.5,
            yaw_rad: 0.75,
        },
        twist: Twist2 {
            x_mps: 0.3,
            y_mps: 0.0,
            yaw_radps: -0.2,
        },
        wheels: [WheelState {
            steer_rad: 0.0,
            speed_mps: 0.3,
            steer_cmd_rad: 0.0,
            speed_cmd_mps: 0.3,
        }; 4]
            .into_iter()
            .collect(),
        mode: SteeringMode::Driving,
        reorientation_count: 0,
        active_source: Some(CmdSource::Guide),
        estop_latched: false,
        odometry: None,
        wheel_fault: None,
    };
    let js = sample_joint_state(ArmSide::Left);
    let w = sample_wrench();
    let sent = wait_for(|| {
        // Repeat until the bridge's subscribers are up (a put before that is lost).
        let n = odom.lock().unwrap().len() as u64;
        futures_put(&base_pub, codec::encode(&state(n)).unwrap());
        futures_put(&js_pub, codec::encode(&js).unwrap());
        futures_put(&w_pub, codec::encode(&w).unwrap());
        odom.lock().unwrap().len() >= 3
            && !joints.lock().unwrap().is_empty()
            && !wrench.lock().unwrap().is_empty()
            && !tf.lock().unwrap().is_empty()
    })
    .await;
    assert!(sent, "the ROS side never received the republished state");

    let odoms = odom.lock().unwrap().clone();
    let gid = gid_of_token(&odom_token);
    for (i, (payload, attachment)) in odoms.iter().enumerate() {
        let o = Odometry::from_cdr(payload).unwrap();
        assert_eq!(
            (o.header.frame_id.as_str(), o.child_frame_id.as_str()),
            ("odom", "base_link")
        );
        assert_eq!((o.position.x, o.position.y), (1.25, -0.5));
        // yaw 0.75 about z.
        assert!((2.0 * o.orientation.z.atan2(o.orientation.w) - 0.75).abs() < 1e-12);
        assert_eq!((o.twist.linear.x, o.twist.angular.z), (0.3, -0.2));
        let a = Attachment::decode(attachment.as_deref().expect("rmw_zenoh requires it")).unwrap();
        assert_eq!(
            a.sequence_number,
            i as i64 + 1,
            "per-publisher sequence from 1"
        );
        assert_eq!(
            a.source_gid, gid,
            "the GID rmw_zenoh derives from the token"
        );
        assert!(a.source_timestamp_ns > 0);
    }
    let t = TfMessage::from_cdr(&tf.lock().unwrap()[0].0).unwrap();
    let tr = &t.transforms[0];
    assert_eq!(
        (tr.header.frame_id.as_str(), tr.child_frame_id.as_str()),
        ("odom", "base_link")
    );
    assert_eq!(
        (tr.translation.x, tr.translation.y, tr.translation.z),
        (1.25, -0.5, 0.0)
    );
    assert!((2.0 * tr.rotation.z.atan2(tr.rotation.w) - 0.75).abs() < 1e-12);
    let j = RosJointState::from_cdr(&joints.lock().unwrap()[0].0).unwrap();
    assert_eq!(
        j.name,
        [
            "left_shoulder_pan",
            "left_shoulder_tilt",
            "left_shoulder_roll",
            "left_elbow"
        ]
    );
    assert_eq!(j.position, vec![0.1, -0.2, 0.3, 1.2]);
    assert_eq!(j.effort, vec![1.0, 2.0, 0.5, -0.25]);
    let wr = WrenchStamped::from_cdr(&wrench.lock().unwrap()[0].0).unwrap();
    assert_eq!((wr.force.x, wr.force.y), (12.0, 3.0));
    // r × f for r = (0.6, 0.4, 0.9), f = (12, 3, 0): (−2.7, 10.8, −3.0).
    let tq = [wr.torque.x, wr.torque.y, wr.torque.z];
    for (got, want) in tq.iter().zip([-2.7, 10.8, -3.0]) {
        assert!((got - want).abs() < 1e-12, "{tq:?}");
    }

    // cmd_vel: a valid twist becomes a `nav` command; malformed and non-planar ones do not.
    let cmd_pub = ros.declare_publisher(CMD_VEL).await.unwrap();
    let twist = |x: f64, yaw: f64, roll: f64| {
        let mut t = Twist::default();
        t.linear.x = x;
        t.angular.z = yaw;
        t.angular.x = roll;
        t.to_cdr()
    };
    let att = |seq: i64| {
        Attachment {
            sequence_number: seq,
            source_timestamp_ns: now_ns() as i64,
            source_gid: [7; 16],
        }
        .encode()
        .to_vec()
    };
    cmd_pub
        .put(twist(0.3, 0.2, 0.0))
        .attachment(att(1))
        .await
        .unwrap();
    assert!(
        wait_for(|| !nav.lock().unwrap().is_empty()).await,
        "no nav command"
    );
    for bad in [
        twist(f64::NAN, 0.0, 0.0),
        twist(0.1, 0.0, 0.5),
        twist(50.0, 0.0, 0.0),
        vec![1, 2, 3],
    ] {
        cmd_pub.put(bad).attachment(att(2)).await.unwrap();
    }
    cmd_pub
        .put(twist(-0.1, 0.0, 0.0))
        .attachment(att(3))
        .await
        .unwrap();
    assert!(wait_for(|| nav.lock().unwrap().len() >= 2).await);
    tokio::time::sleep(Duration::from_millis(200)).await;
    let cmds: Vec<CmdVel> = nav
        .lock()
        .unwrap()
        .iter()
        .map(|(p, _)| codec::decode::<CmdVel>(p).unwrap())
        .collect();
    assert_eq!(cmds.len(), 2, "only the two valid twists: {cmds:?}");
    assert_eq!(
        (cmds[0].x_mps, cmds[0].yaw_radps, cmds[0].source),
        (0.3, 0.2, CmdSource::Nav)
    );
    assert_eq!(cmds[1].x_mps, -0.1);
    assert_eq!(cmds[0].header.source.as_str(), "ros2");
    assert_eq!(cmds[1].header.seq, cmds[0].header.seq + 1);

    // Shut down: the counters say what happened, and the graph forgets the node.
    trigger.trigger();
    let exit = bridge.await.unwrap().unwrap();
    let counter = |n: &str| {
        exit.counters
            .iter()
            .find(|(k, _)| k == n)
            .map_or(0, |(_, v)| *v)
    };
    assert_eq!(counter("ros2.cmd_vel.accepted"), 2);
    assert_eq!(counter("ros2.cmd_vel.refused"), 3);
    assert_eq!(counter("ros2.cmd_vel.malformed"), 1);
    assert_eq!(counter("ros2.cmd_vel.stale"), 0);
    assert!(counter("ros2.put") >= 6);
    assert!(
        wait_for(|| tokens(&graph).is_empty()).await,
        "tokens left: {:?}",
        tokens(&graph)
    );
}

/// `handguide sim <args> --listen tcp/127.0.0.1:<port>` as a process, returned once it
/// listens (a run that exits first fails the test with its output).
async fn sim_listening(args: &[&std::ffi::OsStr], port: u16) -> std::process::Child {
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_handguide"))
        .arg("sim")
        .args(args)
        .args(["--listen", &format!("tcp/127.0.0.1:{port}")])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("RUST_LOG", "warn")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        if child.try_wait().unwrap().is_some() {
            let out = child.wait_with_output().unwrap();
            panic!(
                "the run ended before listening:\n{}\n{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
        }
        assert!(t0.elapsed() < WAIT, "the run never listened on {port}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    child
}

/// Fire-and-forget put from a sync closure (the wait loop polls).
fn futures_put(p: &zenoh::pubsub::Publisher<'static>, bytes: Vec<u8>) {
    use zenoh::Wait;
    let _ = p.put(bytes).wait();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_accept_cmd_vel_there_is_no_subscription_and_no_command() {
    let (bridge_session, ros, _) = pair().await;
    let (nav, _s) = watch(&ros, &format!("{NS}/cmd_vel/*")).await;
    let (graph, _graph_sub) = ros2_graph_watch(&ros).await;
    let (trigger, shutdown) = shutdown_pair();
    let config = Ros2NodeConfig {
        namespace: NS.into(),
        ..Ros2NodeConfig::default()
    };
    let bridge = tokio::spawn(run_ros2_node(config, bridge_session.clone(), shutdown));
    assert!(
        wait_for(|| tokens(&graph).len() == 8).await,
        "{:?}",
        tokens(&graph)
    );
    assert!(!tokens(&graph).iter().any(|t| t.contains("/MS/")));
    let cmd_pub = ros.declare_publisher(CMD_VEL).await.unwrap();
    let mut t = Twist::default();
    t.linear.x = 0.2;
    for _ in 0..10 {
        cmd_pub.put(t.to_cdr()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    tokio::time::sleep(Duration::from_millis(200)).await;
    assert!(nav.lock().unwrap().is_empty());
    trigger.trigger();
    bridge.await.unwrap().unwrap();
}

/// The ROS namespace, the domain and the frame ids are the configuration's: keys, tokens and
/// headers follow them.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_ros_namespace_domain_and_frames_are_the_configurations() {
    let (bridge_session, ros, port) = pair().await;
    let odom_key = "3/irl1/odom/nav_msgs::msg::dds_::Odometry_/\
                    RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0";
    let (odom, _s) = watch(&ros, odom_key).await;
    let (graph, _graph_sub) = ros2_graph_watch_in(&ros, 3).await;
    let (trigger, shutdown) = shutdown_pair();
    let config = Ros2NodeConfig {
        namespace: NS.into(),
        ros_domain_id: 3,
        ros_namespace: "/irl1".into(),
        ros_node: "bridge".into(),
        odom_frame: "irl1/odom".into(),
        base_frame: "irl1/base_link".into(),
        ..Ros2NodeConfig::default()
    };
    let bridge = tokio::spawn(run_ros2_node(config, bridge_session.clone(), shutdown));
    let zid = bridge_session.zid().to_string();
    assert!(
        wait_for(|| tokens(&graph).len() == 8).await,
        "{:?}",
        tokens(&graph)
    );
    let live = tokens(&graph);
    assert!(
        live.contains(&format!("@ros2_lv/3/{zid}/0/0/NN/%/%irl1/bridge")),
        "{live:?}"
    );
    assert!(
        live.iter().any(|t| t.starts_with(&format!(
            "@ros2_lv/3/{zid}/0/1/MP/%/%irl1/bridge/%irl1%odom/nav_msgs::msg::dds_::Odometry_/"
        ))),
        "{live:?}"
    );
    let hg = zenoh::open(loopback_config(None, &[port]).unwrap())
        .await
        .unwrap();
    let base_pub = hg
        .declare_publisher(format!("{NS}/base/state"))
        .await
        .unwrap();
    let wheel = WheelState {
        steer_rad: 0.0,
        speed_mps: 0.0,
        steer_cmd_rad: 0.0,
        speed_cmd_mps: 0.0,
    };
    let got = wait_for(|| {
        let state = BaseState {
            header: header("base", 1),
            pose: Pose2::default(),
            twist: Twist2::default(),
            wheels: [wheel; 4].into_iter().collect(),
            mode: SteeringMode::Stopped,
            reorientation_count: 0,
            active_source: None,
            estop_latched: false,
            odometry: None,
            wheel_fault: None,
        };
        futures_put(&base_pub, codec::encode(&state).unwrap());
        !odom.lock().unwrap().is_empty()
    })
    .await;
    assert!(got, "no odometry on {odom_key}");
    let o = Odometry::from_cdr(&odom.lock().unwrap()[0].0).unwrap();
    assert_eq!(o.header.frame_id, "irl1/odom");
    assert_eq!(o.child_frame_id, "irl1/base_link");
    trigger.trigger();
    bridge.await.unwrap().unwrap();
}

/// `handguide sim --ros2`: a ROS 2 system joining the embedded run through `--listen` sees
/// the walk as odometry in simulated time, from a node in its graph.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_embedded_simulation_is_visible_to_ros2_through_its_listen_endpoint() {
    let port = free_loopback_port().unwrap();
    let child = sim_listening(
        &[
            "--scenario".as_ref(),
            "turn-in-place-stick".as_ref(),
            "--realtime".as_ref(),
            "--ros2".as_ref(),
        ],
        port,
    )
    .await;
    let ros = zenoh::open(loopback_config(None, &[port]).unwrap())
        .await
        .unwrap();
    let (odom, _s) = watch(&ros, ODOM).await;
    let (graph, _graph_sub) = ros2_graph_watch(&ros).await;
    let out = tokio::task::spawn_blocking(move || child.wait_with_output().unwrap())
        .await
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let seen = graph.lock().unwrap().clone();
    assert!(
        seen.iter()
            .any(|(k, put)| *put && k.ends_with("/NN/%/%/handguide")),
        "the bridge's node never appeared: {seen:?}"
    );
    let stamps: Vec<f64> = odom
        .lock()
        .unwrap()
        .iter()
        .map(|(p, _)| {
            let o = Odometry::from_cdr(p).unwrap();
            f64::from(o.header.stamp.sec) + f64::from(o.header.stamp.nanosec) * 1e-9
        })
        .collect();
    // 4 s of base states at 100 Hz in simulated time; the first ones may go before the link.
    assert!(stamps.len() > 200, "{} odometry messages", stamps.len());
    assert!(
        stamps.windows(2).all(|w| w[0] < w[1]),
        "stamps out of order"
    );
    assert!(
        *stamps.last().unwrap() <= 4.1,
        "not simulated time: {stamps:?}"
    );
}

/// `handguide sim --ros2`: a ROS 2 `cmd_vel` drives the simulated base while nobody pulls the
/// arms (the embedded guide yields the base then), under the base's own arbitration: the
/// robot goes forward as commanded and stops once the commands stop.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_ros2_cmd_vel_drives_the_simulated_base_while_nobody_pulls() {
    let dir = std::env::temp_dir().join(format!("hg_ros2_drive.{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scenario = dir.join("idle.toml");
    std::fs::write(
        &scenario,
        "name = \"idle\"\ndescription = \"nobody touches the arms\"\nworld = \"open\"\n\
         start_pose = \"origin\"\nduration_s = 6.0\n\n[operator]\nkind = \"scripted\"\nsegments = []\n",
    )
    .unwrap();
    let port = free_loopback_port().unwrap();
    let child = sim_listening(
        &[
            "--realtime".as_ref(),
            "--ros2".as_ref(),
            "--scenario".as_ref(),
            scenario.as_os_str(),
        ],
        port,
    )
    .await;
    let ros = zenoh::open(loopback_config(None, &[port]).unwrap())
        .await
        .unwrap();
    let (odom, _s) = watch(&ros, ODOM).await;
    let cmd_pub = ros.declare_publisher(CMD_VEL).await.unwrap();
    // 0.2 m/s forward at 20 Hz for 2.5 s, as a navigation controller would publish.
    let mut twist = Twist::default();
    twist.linear.x = 0.2;
    let send_from = Instant::now();
    let mut seq = 0;
    while send_from.elapsed() < Duration::from_millis(2500) {
        seq += 1;
        let attachment = Attachment {
            sequence_number: seq,
            source_timestamp_ns: now_ns() as i64,
            source_gid: [9; 16],
        };
        cmd_pub
            .put(twist.to_cdr())
            .attachment(attachment.encode().to_vec())
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let out = tokio::task::spawn_blocking(move || child.wait_with_output().unwrap())
        .await
        .unwrap();
    assert!(
        out.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let odoms: Vec<Odometry> = odom
        .lock()
        .unwrap()
        .iter()
        .map(|(p, _)| Odometry::from_cdr(p).unwrap())
        .collect();
    let last = odoms.last().expect("odometry heard");
    let fastest = odoms
        .iter()
        .map(|o| o.twist.linear.x)
        .fold(f64::MIN, f64::max);
    println!(
        "{} commands sent, {} odometry, fastest {fastest:.3} m/s, final x {:.3} m, final speed {:.3} m/s",
        seq,
        odoms.len(),
        last.position.x,
        last.twist.linear.x
    );
    // Forward, never faster than commanded (0.200 m/s reached on the idle machine; a loaded
    // one can starve the 20 Hz sender into watchdog stops before the ramp is done).
    assert!(
        (0.05..=0.21).contains(&fastest),
        "the base did not follow the commanded 0.2 m/s: {fastest}"
    );
    // How far depends on how much simulated time 2.5 s of wall time was (a loaded machine
    // slows the realtime simulator: 0.40 m idle, 0.10 m seen with the suite running beside).
    assert!(
        last.position.x > 0.05,
        "it did not go forward: {}",
        last.position.x
    );
    assert!(
        last.position.y.abs() < 0.05,
        "it went sideways: {}",
        last.position.y
    );
    assert!(
        last.twist.linear.x.abs() < 0.01,
        "still moving {} m/s after the commands stopped",
        last.twist.linear.x
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// An independent reader: rerun's own ROS 2 decoder (`re_ros_msg`, what its MCAP importer
/// uses) parses each `ros2msg` schema the recordings carry and decodes the bridge's CDR
/// payloads with it alone — the schema text and the bytes agree with a third-party reading
/// of the ROS 2 definitions.
#[test]
fn rerun_s_ros2_decoder_reads_our_schemas_and_payloads() {
    use handguide_protocol::ros2::convert::{self, Frames};
    use handguide_protocol::ros2::msgs::RosMessage;
    use re_ros_msg::MessageSchema;
    use re_ros_msg::deserialize::primitive_array::PrimitiveArray;
    use re_ros_msg::deserialize::{MapResolver, Value, decode_message};

    fn decode<M: RosMessage>(m: &M) -> Value {
        let ty = M::TYPE;
        let name = format!("{}/{}", ty.package, ty.name);
        let schema = MessageSchema::parse(&name, &ty.ros2msg_schema())
            .unwrap_or_else(|e| panic!("{name}: rerun refuses the schema: {e:#}"));
        let resolver = MapResolver::new(
            std::iter::once((name.clone(), &schema.spec))
                .chain(schema.dependencies.iter().map(|d| (d.name.clone(), d))),
        );
        let payload = m.to_cdr();
        let mut reader = re_cdr::CdrReader::<re_cdr::LittleEndian>::new(&payload[4..]);
        decode_message(&mut reader, &schema.spec, &resolver)
            .unwrap_or_else(|e| panic!("{name}: rerun cannot decode the payload: {e}"))
    }
    fn field<'a>(v: &'a Value, path: &str) -> &'a Value {
        path.split('.').fold(v, |v, k| match v {
            Value::Message(m) => m.get(k).unwrap_or_else(|| panic!("no field {k} in {v:?}")),
            other => panic!("{k}: not a message: {other:?}"),
        })
    }
    let f64_of = |v: &Value| match v {
        Value::F64(x) => *x,
        other => panic!("not a float64: {other:?}"),
    };
    let text = |v: &Value| match v {
        Value::String(s) => s.clone(),
        other => panic!("not a string: {other:?}"),
    };

    let frames = Frames::default();
    let state = BaseState {
        header: header("base", 3),
        pose: Pose2 {
            x_m: 1.5,
            y_m: -0.25,
            yaw_rad: 0.6,
        },
        twist: Twist2 {
            x_mps: 0.3,
            y_mps: 0.05,
            yaw_radps: -0.2,
        },
        wheels: Default::default(),
        mode: SteeringMode::Driving,
        reorientation_count: 0,
        active_source: None,
        estop_latched: false,
        odometry: None,
        wheel_fault: None,
    };
    let odom = decode(&convert::odometry(&state, &frames));
    assert_eq!(text(field(&odom, "header.frame_id")), "odom");
    assert_eq!(text(field(&odom, "child_frame_id")), "base_link");
    assert_eq!(f64_of(field(&odom, "pose.pose.position.x")), 1.5);
    assert_eq!(f64_of(field(&odom, "pose.pose.position.y")), -0.25);
    assert!((f64_of(field(&odom, "pose.pose.orientation.z")) - (0.3f64).sin()).abs() < 1e-12);
    assert_eq!(f64_of(field(&odom, "twist.twist.linear.y")), 0.05);
    assert_eq!(f64_of(field(&odom, "twist.twist.angular.z")), -0.2);
    match field(&odom, "pose.covariance") {
        Value::PrimitiveArray(PrimitiveArray::F64(c)) => assert_eq!(c.len(), 36),
        other => panic!("covariance: {other:?}"),
    }
    let tf = decode(&convert::tf(&state, &frames));
    match field(&tf, "transforms") {
        Value::Sequence(t) => {
            assert_eq!(t.len(), 1);
            assert_eq!(text(field(&t[0], "child_frame_id")), "base_link");
            assert_eq!(f64_of(field(&t[0], "transform.translation.x")), 1.5);
        }
        other => panic!("transforms: {other:?}"),
    }
    let ts = decode(&convert::twist_stamped(&state, &frames));
    assert_eq!(f64_of(field(&ts, "twist.linear.x")), 0.3);

    let js = sample_joint_state(ArmSide::Right);
    let names: Vec<String> = ["a", "b", "c", "d"].map(String::from).to_vec();
    let j = decode(&convert::joint_state(&js, &names).unwrap());
    match (field(&j, "name"), field(&j, "position")) {
        (
            Value::PrimitiveSeq(PrimitiveArray::String(n)),
            Value::PrimitiveSeq(PrimitiveArray::F64(p)),
        ) => {
            assert_eq!(n, &names);
            assert_eq!(p, &vec![0.1, -0.2, 0.3, 1.2]);
        }
        other => panic!("joint state: {other:?}"),
    }
    let w = sample_wrench();
    let wr = decode(&convert::wrench(&w, &frames));
    assert_eq!(f64_of(field(&wr, "wrench.force.x")), 12.0);
    assert!((f64_of(field(&wr, "wrench.torque.z")) + 3.0).abs() < 1e-12);
    let mut t = Twist::default();
    t.angular.z = 0.4;
    assert_eq!(f64_of(field(&decode(&t), "angular.z")), 0.4);
}

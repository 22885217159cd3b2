//! `handguide record` and `handguide replay` as processes over Zenoh on loopback: what a
//! session puts under the namespace is recorded byte for byte in order (and nothing outside
//! it); replayed into a second recorder, the same messages come back byte for byte, in the
//! same order; bad input is refused with an error, not a panic.

#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use handguide::recording::{Recorded, read};
use handguide::zenoh_config::{free_loopback_port, loopback_config};
use handguide_protocol::codec;
use handguide_protocol::msg::{CmdSource, CmdVel};
use handguide_protocol::{Header, NodeName};

fn dir(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hg-recording-{}-{test}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn handguide(args: &[String], log: &Path) -> Child {
    Command::new(env!("CARGO_BIN_EXE_handguide"))
        .args(args)
        .env("RUST_LOG", "info")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log).unwrap())
        .spawn()
        .unwrap()
}

fn args(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| (*s).to_owned()).collect()
}

/// SIGINT, then the exit status within 20 s.
fn interrupt(mut c: Child) -> std::process::ExitStatus {
    let ok = Command::new("kill")
        .args(["-INT", &c.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
    wait(&mut c)
}

fn wait(c: &mut Child) -> std::process::ExitStatus {
    let end = Instant::now() + Duration::from_secs(20);
    loop {
        if let Some(s) = c.try_wait().unwrap() {
            return s;
        }
        if Instant::now() > end {
            let _ = c.kill();
            panic!("a handguide process did not exit within 20 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn cmd(seq: u64) -> Vec<u8> {
    codec::encode(&CmdVel {
        header: Header::new(NodeName::new("guide").unwrap(), seq, 1_000 + seq),
        source: CmdSource::Guide,
        x_mps: 0.01 * seq as f64,
        y_mps: 0.0,
        yaw_radps: -0.02 * seq as f64,
    })
    .unwrap()
}

/// Waits until `p` has a subscriber (Zenoh puts only where it knows one).
async fn matched(p: &zenoh::pubsub::Publisher<'_>, log: &Path) {
    let end = Instant::now() + Duration::from_secs(20);
    while !p.matching_status().await.unwrap().matching() {
        assert!(
            Instant::now() < end,
            "no subscriber of {} within 20 s; recorder log:\n{}",
            p.key_expr(),
            std::fs::read_to_string(log).unwrap_or_default()
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

fn keys_and_payloads(r: &[Recorded]) -> Vec<(String, Vec<u8>)> {
    r.iter()
        .map(|m| (m.key.clone(), m.payload.clone()))
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_recording_holds_what_was_put_in_order_and_its_replay_puts_the_same_bytes_again() {
    let d = dir("roundtrip");
    let (p_test, p_rec2) = (free_loopback_port().unwrap(), free_loopback_port().unwrap());
    let session = zenoh::open(loopback_config(Some(p_test), &[]).unwrap())
        .await
        .unwrap();
    let connect = format!("tcp/127.0.0.1:{p_test}");
    let (a, b) = (d.join("a.mcap"), d.join("b.mcap"));
    let zflags = ["--no-multicast-scouting", "--connect", connect.as_str()];

    // 1. Record what this session puts: valid messages, junk, and a key outside the namespace.
    let rec_log = d.join("record-a.log");
    let mut rec_args = args(&[
        "record",
        "--mcap",
        a.to_str().unwrap(),
        "--namespace",
        "irl1",
    ]);
    rec_args.extend(args(&zflags));
    let recorder = handguide(&rec_args, &rec_log);
    let keys = [
        "irl1/cmd_vel/guide",
        "irl1/torso/arm/left/joint_state",
        "irl1/estop",
    ];
    let mut pubs = Vec::new();
    for k in keys {
        let p = session.declare_publisher(k).await.unwrap();
        matched(&p, &rec_log).await;
        pubs.push(p);
    }
    let outside = session
        .declare_publisher("other/cmd_vel/guide")
        .await
        .unwrap();
    let mut sent: Vec<(String, Vec<u8>)> = Vec::new();
    for i in 0..120u64 {
        let k = (i % 3) as usize;
        let payload = if k == 1 {
            // Junk on a data key: recorded as it came, not judged.
            vec![0xa1, 0x00, i as u8, 0xff]
        } else {
            cmd(i)
        };
        pubs[k].put(payload.clone()).await.unwrap();
        outside.put(cmd(i)).await.unwrap();
        sent.push((keys[k].to_owned(), payload));
        if i % 10 == 0 {
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let status = interrupt(recorder);
    assert!(status.success(), "record exited {status}");
    let recorded = read(&a).unwrap();
    assert_eq!(
        keys_and_payloads(&recorded),
        sent,
        "the recording differs from what was put"
    );
    // Log times are the header stamps where there is a header; receive times never go back.
    for (m, (_, p)) in recorded.iter().zip(&sent) {
        if let Ok(h) = codec::decode_header(p) {
            assert_eq!(m.log_time_ns, h.stamp_ns);
        }
    }
    assert!(
        recorded
            .windows(2)
            .all(|w| w[0].received_ns <= w[1].received_ns)
    );

    // 2. Replay it into a second recorder, as fast as it goes.
    let rec2_log = d.join("record-b.log");
    let listen2 = format!("tcp/127.0.0.1:{p_rec2}");
    let mut rec2_args = args(&[
        "record",
        "--mcap",
        b.to_str().unwrap(),
        "--namespace",
        "irl1",
    ]);
    rec2_args.extend(args(&["--no-multicast-scouting", "--listen", &listen2]));
    let recorder2 = handguide(&rec2_args, &rec2_log);
    let connect2 = format!("tcp/127.0.0.1:{p_rec2}");
    let mut replayer = handguide(
        &args(&[
            "replay",
            a.to_str().unwrap(),
            "--speed",
            "inf",
            "--wait-s",
            "20",
            "--no-multicast-scouting",
            "--connect",
            &connect2,
        ]),
        &d.join("replay.log"),
    );
    let status = wait(&mut replayer);
    assert!(
        status.success(),
        "replay exited {status}: {}",
        std::fs::read_to_string(d.join("replay.log")).unwrap_or_default()
    );
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(interrupt(recorder2).success());
    let again = read(&b).unwrap();
    assert_eq!(
        keys_and_payloads(&again),
        keys_and_payloads(&recorded),
        "the replay did not put the recording back byte for byte in order"
    );
    session.close().await.unwrap();
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn bad_files_and_flags_are_refused_with_an_error_not_a_panic() {
    let d = dir("bad");
    let junk = d.join("junk.mcap");
    std::fs::write(&junk, b"this is not an MCAP file").unwrap();
    for (argv, what) in [
        (
            args(&["replay", junk.to_str().unwrap(), "--no-multicast-scouting"]),
            "MCAP",
        ),
        (
            args(&["replay", "/nonexistent/x.mcap", "--no-multicast-scouting"]),
            "/nonexistent/x.mcap",
        ),
        (
            args(&["replay", junk.to_str().unwrap(), "--speed", "0"]),
            "--speed",
        ),
        (
            args(&["record", "--mcap", "/nonexistent/dir/x.mcap"]),
            "/nonexistent/dir/x.mcap",
        ),
        (
            args(&[
                "record",
                "--mcap",
                d.join("y.mcap").to_str().unwrap(),
                "--duration-s=-1",
            ]),
            "--duration-s",
        ),
    ] {
        let log = d.join("bad.log");
        let mut c = handguide(&argv, &log);
        let status = wait(&mut c);
        let text = std::fs::read_to_string(&log).unwrap();
        assert!(!status.success(), "{argv:?} succeeded");
        assert!(!text.contains("panicked"), "{argv:?} panicked:\n{text}");
        assert!(
            text.contains(what),
            "{argv:?}: no mention of {what:?} in\n{text}"
        );
    }
    let _ = std::fs::remove_dir_all(&d);
}

/// `handguide sim --mcap`: the embedded run's traffic, as its nodes put it. The base steps
/// at 100 Hz and publishes its state every step: a 4 s run holds ~400 states, each a valid
/// `BaseState` stamped in simulated time, in order, with the stamp as the log time.
#[test]
fn the_embedded_sim_records_its_run_through_the_nodes() {
    use handguide_protocol::msg::BaseState;
    let d = dir("sim");
    let file = d.join("run.mcap");
    let out = Command::new(env!("CARGO_BIN_EXE_handguide"))
        .args(["sim", "--scenario", "turn-in-place-stick", "--mcap"])
        .arg(&file)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env("RUST_LOG", "warn")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("completed in 4.00 s"), "{stdout}");
    let recorded = read(&file).unwrap();
    let of = |key: &str| -> Vec<&Recorded> { recorded.iter().filter(|m| m.key == key).collect() };
    let states = of("irl1/base/state");
    assert!(
        (390..=410).contains(&states.len()),
        "{} base states in a 4 s run at 100 Hz",
        states.len()
    );
    let mut last = None;
    for m in &states {
        let s: BaseState = codec::decode(&m.payload).unwrap();
        assert_eq!(m.log_time_ns, s.header.stamp_ns);
        assert!(last < Some(s.header.stamp_ns), "stamps out of order");
        last = Some(s.header.stamp_ns);
    }
    assert!(
        last.unwrap() >= 3_900_000_000,
        "the last state at {last:?} ns of 4 s"
    );
    // The gamepad's commands and the CAN tunnel are in it too.
    assert!(!of("irl1/cmd_vel/teleop").is_empty());
    assert!(!of("irl1/sim/can/base/to_devices").is_empty());

    // In lockstep the simulator publishes only the ticks somebody waits for: the arm's
    // exchanges every 5 ms (the 100 Hz steps are among them), not the 1 kHz physics ticks
    // (docs/NODES.md, "Lockstep simulation"); a clock said again while it waits is the
    // same tick. The arm acknowledges once per burst of steps, and the devices' frames of
    // the ticks between go out stamped with their own ticks, in order.
    use handguide_protocol::msg::{CanFrames, SimClock};
    let ticks: std::collections::BTreeSet<u64> = of("irl1/sim/clock")
        .iter()
        .map(|m| codec::decode::<SimClock>(&m.payload).unwrap().sim_time_ns)
        .collect();
    assert!(
        ticks.iter().all(|t| t % 5_000_000 == 0),
        "a clock off the arm's exchange ticks: {:?}",
        ticks.iter().find(|t| *t % 5_000_000 != 0)
    );
    assert!(
        (790..=802).contains(&ticks.len()),
        "{} ticks published in a 4 s run",
        ticks.len()
    );
    let arm_acks = of("irl1/sim/tick_done/arm").len();
    assert!(
        (790..=900).contains(&arm_acks),
        "{arm_acks} acknowledgements of the 1 kHz arm in 4 s"
    );
    for bus in ["torso", "base"] {
        let stamps: Vec<u64> = of(&format!("irl1/sim/can/{bus}/from_devices"))
            .iter()
            .map(|m| {
                codec::decode::<CanFrames>(&m.payload)
                    .unwrap()
                    .header
                    .stamp_ns
            })
            .collect();
        assert!(
            stamps.len() > 800,
            "{} device batches on {bus}",
            stamps.len()
        );
        assert!(
            stamps.windows(2).all(|w| w[0] < w[1]),
            "{bus}: device batches out of order"
        );
        assert!(
            stamps.iter().any(|t| t % 5_000_000 != 0),
            "{bus}: the frames of the ticks between exchanges are missing"
        );
    }

    // The ROS 2 view (docs/ROS2.md, "MCAP"): a `cdr` channel per ROS topic with its
    // `ros2msg` schema; one odometry per base state, same stamps; joint states of both arms.
    use handguide_protocol::ros2::msgs::{JointState, Odometry, RosMessage};
    let bytes = std::fs::read(&file).unwrap();
    let mut odom = Vec::new();
    let mut joints = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.message_encoding == "cbor" {
            // Every CBOR channel of a run names its message's JSON Schema.
            let schema = m.channel.schema.as_ref().unwrap_or_else(|| {
                panic!("{}: a cbor channel without its schema", m.channel.topic)
            });
            assert_eq!(schema.encoding, "jsonschema");
            let kind = handguide_protocol::msg::schema::kind_of_key(
                m.channel.topic.strip_prefix("irl1/").unwrap(),
            )
            .unwrap();
            assert_eq!(schema.name, format!("handguide.{kind}"));
            let json: serde_json::Value = serde_json::from_slice(&schema.data).unwrap();
            assert_eq!(json["type"], "object", "{}", m.channel.topic);
            continue;
        }
        if m.channel.message_encoding == "json" {
            assert_eq!(m.channel.topic, "irl1/sim/summary");
            continue;
        }
        let schema = m
            .channel
            .schema
            .as_ref()
            .expect("a cdr channel has its schema");
        assert_eq!(schema.encoding, "ros2msg");
        match m.channel.topic.as_str() {
            "/odom" => {
                assert_eq!(schema.name, "nav_msgs/msg/Odometry");
                let text = String::from_utf8(schema.data.to_vec()).unwrap();
                assert!(
                    text.contains("MSG: geometry_msgs/PoseWithCovariance\n"),
                    "{text}"
                );
                let o = Odometry::from_cdr(&m.data).unwrap();
                let ns = o.header.stamp.sec as u64 * 1_000_000_000 + o.header.stamp.nanosec as u64;
                assert_eq!(ns, m.log_time);
                odom.push(ns);
            }
            "/left_arm/joint_states" | "/right_arm/joint_states" => {
                assert_eq!(schema.name, "sensor_msgs/msg/JointState");
                assert_eq!(JointState::from_cdr(&m.data).unwrap().name.len(), 4);
                joints += 1;
            }
            _ => {}
        }
    }
    let stamps: Vec<u64> = states
        .iter()
        .map(|m| {
            codec::decode::<BaseState>(&m.payload)
                .unwrap()
                .header
                .stamp_ns
        })
        .collect();
    assert_eq!(odom, stamps, "one /odom per base state");
    assert!(joints > 0, "no joint states in the ROS 2 view");
    let _ = std::fs::remove_dir_all(&d);
}

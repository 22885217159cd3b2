//! MCAP recordings of a namespace, and their replay (`handguide record`, `handguide replay`;
//! docs/VISUALISATION.md, "MCAP recordings").
//!
//! A recording holds every sample put under `<ns>/**` while it ran, byte for byte as it
//! came off the wire, in the order the recorder's session received it: one MCAP channel per
//! key expression (topic = the key, message encoding `cbor`, the schema record of its
//! message kind: a JSON Schema of the CBOR payload's JSON equivalent, named
//! `handguide.<kind>`, from `handguide_protocol::msg::schema`; the channel's metadata names
//! the wire schema version; `<ns>/sim/summary` is `json`, without schema), and per message
//!
//! - `log_time`: the message's own header stamp (`header.stamp_ns`: the sender's clock, wall
//!   time on the robot, simulated time in simulation), or, for a payload whose header does
//!   not decode (junk is recorded too: it is what was on the wire), the receive time;
//! - `publish_time`: the receive time on the recorder's wall clock (Unix ns), which is also
//!   what a replay paces itself by;
//! - `sequence`: per channel, from 0, in receive order.
//!
//! Beside them, the robot's state in its ROS 2 form (docs/ROS2.md, "MCAP"): each base state,
//! joint state and hand-force estimate is also written, converted as `handguide ros2`
//! converts it, to a channel of message encoding `cdr` with a `ros2msg` schema (`/odom`,
//! `/tf`, `/base/twist`, `/<side>_arm/joint_states`, `/<side>_arm/wrench`), so Foxglove and
//! the MCAP ROS 2 readers decode them with no plug-in; joint names are the built-in IRL-1
//! description's. Those channels are a view of the CBOR ones: a replay skips them.
//!
//! Deletions and liveliness tokens are not samples of the data and are not recorded.
//! Messages are written uncompressed (readers need no codec). A simulated run records about
//! 1 MB per simulated second, most of it the CAN tunnel (measured: 4.2 MB for the 4 s
//! `turn-in-place-stick`).

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use handguide_protocol::msg::schema;
use handguide_protocol::{SCHEMA_VERSION, codec};
use zenoh::sample::SampleKind;

use crate::clock::{Clock, WallClock};
use crate::runtime::NodeError;

/// The message encoding of every channel (MCAP's well-known name for CBOR).
pub const MESSAGE_ENCODING: &str = "cbor";

/// The message encoding of `<ns>/sim/summary` (the simulator's run summary is JSON).
pub const JSON_MESSAGE_ENCODING: &str = "json";

/// The schema encoding of the CBOR channels' schema records.
pub const JSON_SCHEMA_ENCODING: &str = "jsonschema";

/// The message encoding of the ROS 2 view channels (MCAP's well-known name for ROS 2 CDR).
pub const ROS2_MESSAGE_ENCODING: &str = "cdr";

/// The schema encoding of the ROS 2 view channels.
pub const ROS2_SCHEMA_ENCODING: &str = "ros2msg";

/// Channel metadata key holding the wire schema version the recorder was built with.
pub const SCHEMA_VERSION_KEY: &str = "handguide.schema_version";

/// Why a recording could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    /// The file could not be created, opened or read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// What the OS said.
        source: std::io::Error,
    },
    /// The MCAP writer or reader refused (a file that is not MCAP, cut short, corrupt).
    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    /// A channel of the file is not one of ours (another encoding).
    #[error(
        "channel {topic:?}: message encoding {encoding:?}, expected {MESSAGE_ENCODING:?} or \
         {JSON_MESSAGE_ENCODING:?} (or {ROS2_MESSAGE_ENCODING:?}, skipped)"
    )]
    Encoding {
        /// The channel's topic.
        topic: String,
        /// Its message encoding.
        encoding: String,
    },
}

/// Writes samples to an MCAP file, one channel per key; see the module docs.
pub struct Recorder<W: Write + Seek> {
    writer: mcap::Writer<W>,
    channels: HashMap<String, (u16, u32)>,
    schemas: HashMap<&'static str, u16>,
    messages: u64,
    ros2: Ros2View,
}

/// The ROS 2 view channels of a recording.
struct Ros2View {
    schemas: HashMap<&'static str, u16>,
    channels: HashMap<String, (u16, u32)>,
    joint_names: [Vec<String>; 2],
    frames: handguide_protocol::ros2::convert::Frames,
    messages: u64,
}

impl Ros2View {
    fn new() -> Self {
        use handguide_protocol::ros2::convert::joint_names;
        let robot = handguide_protocol::robot::RobotDescription::irl1();
        Ros2View {
            schemas: HashMap::new(),
            channels: HashMap::new(),
            joint_names: [
                joint_names(&robot, ArmSide::Left),
                joint_names(&robot, ArmSide::Right),
            ],
            frames: Default::default(),
            messages: 0,
        }
    }
}

use handguide_protocol::msg::ArmSide;
use handguide_protocol::ros2::msgs::RosMessage;
use handguide_protocol::ros2::types::TypeDef;

/// One ROS 2 view message: topic, type, CDR payload, log time.
type RosView = (String, &'static TypeDef, Vec<u8>, u64);

fn view<M: RosMessage>(topic: String, m: &M, log_time: u64) -> RosView {
    (topic, M::TYPE, m.to_cdr(), log_time)
}

impl Recorder<BufWriter<File>> {
    /// A recording into a new file at `path` (truncated if it exists).
    pub fn create(path: &Path) -> Result<Self, RecordingError> {
        let file = File::create(path).map_err(|source| RecordingError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Recorder::new(BufWriter::new(file))
    }
}

impl<W: Write + Seek> Recorder<W> {
    /// A recording into `w`.
    pub fn new(w: W) -> Result<Self, RecordingError> {
        let writer = mcap::WriteOptions::new()
            .compression(None)
            .profile("handguide")
            .create(w)?;
        Ok(Recorder {
            writer,
            channels: HashMap::new(),
            schemas: HashMap::new(),
            messages: 0,
            ros2: Ros2View::new(),
        })
    }

    /// Records one sample of `key` received at `received_ns` (Unix ns).
    pub fn record(
        &mut self,
        key: &str,
        payload: &[u8],
        received_ns: u64,
    ) -> Result<(), RecordingError> {
        let (channel_id, sequence) = match self.channels.get_mut(key) {
            Some((id, seq)) => {
                *seq = seq.wrapping_add(1);
                (*id, *seq)
            }
            None => {
                let metadata =
                    BTreeMap::from([(SCHEMA_VERSION_KEY.to_owned(), SCHEMA_VERSION.to_string())]);
                let kind = key
                    .split_once('/')
                    .and_then(|(_, rest)| schema::kind_of_key(rest));
                let (schema_id, encoding) = match kind {
                    Some(schema::SIM_SUMMARY_KIND) => (0, JSON_MESSAGE_ENCODING),
                    Some(kind) => (self.json_schema(kind)?, MESSAGE_ENCODING),
                    None => (0, MESSAGE_ENCODING),
                };
                let id = self
                    .writer
                    .add_channel(schema_id, key, encoding, &metadata)?;
                self.channels.insert(key.to_owned(), (id, 0));
                (id, 0)
            }
        };
        let log_time = codec::decode_header(payload).map_or(received_ns, |h| h.stamp_ns);
        self.writer.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id,
                sequence,
                log_time,
                publish_time: received_ns,
            },
            payload,
        )?;
        self.messages += 1;
        self.record_ros2(key, payload, received_ns)
    }

    /// The id of the schema record of message kind `kind` (written on first use); 0 (no
    /// schema) for a kind without one.
    fn json_schema(&mut self, kind: &'static str) -> Result<u16, RecordingError> {
        if let Some(id) = self.schemas.get(kind) {
            return Ok(*id);
        }
        let id = match schema::json_schema(kind) {
            Some(text) => self.writer.add_schema(
                &format!("handguide.{kind}"),
                JSON_SCHEMA_ENCODING,
                text.as_bytes(),
            )?,
            None => 0,
        };
        self.schemas.insert(kind, id);
        Ok(id)
    }

    /// The ROS 2 form of a base state, joint state or hand-force estimate (nothing for
    /// other keys, or for a payload that does not decode: its CBOR channel has it as is).
    fn record_ros2(
        &mut self,
        key: &str,
        payload: &[u8],
        received_ns: u64,
    ) -> Result<(), RecordingError> {
        use handguide_protocol::msg::{ArmWrench, BaseState, JointState};
        use handguide_protocol::ros2::convert;
        let Some((_, rest)) = key.split_once('/') else {
            return Ok(());
        };
        let frames = &self.ros2.frames;
        let mut out: Vec<RosView> = Vec::new();
        match rest {
            "base/state" => {
                if let Ok(m) = codec::decode::<BaseState>(payload) {
                    let t = m.header.stamp_ns;
                    out.push(view("/odom".into(), &convert::odometry(&m, frames), t));
                    out.push(view(
                        "/base/twist".into(),
                        &convert::twist_stamped(&m, frames),
                        t,
                    ));
                    out.push(view("/tf".into(), &convert::tf(&m, frames), t));
                }
            }
            _ => {
                let Some((side, what)) = rest
                    .strip_prefix("torso/arm/")
                    .and_then(|r| r.split_once('/'))
                else {
                    return Ok(());
                };
                let side = match side {
                    "left" => ArmSide::Left,
                    "right" => ArmSide::Right,
                    _ => return Ok(()),
                };
                let prefix = format!("/{}_arm/", side.as_str());
                match what {
                    "joint_state" => {
                        if let Ok(m) = codec::decode::<JointState>(payload)
                            && let Ok(j) =
                                convert::joint_state(&m, &self.ros2.joint_names[side as usize])
                        {
                            out.push(view(prefix + "joint_states", &j, m.header.stamp_ns));
                        }
                    }
                    "wrench" => {
                        if let Ok(m) = codec::decode::<ArmWrench>(payload) {
                            let w = convert::wrench(&m, frames);
                            out.push(view(prefix + "wrench", &w, m.header.stamp_ns));
                        }
                    }
                    _ => {}
                }
            }
        }
        for (topic, ty, bytes, log_time) in out {
            let (channel_id, sequence) = match self.ros2.channels.get_mut(&topic) {
                Some((id, seq)) => {
                    *seq = seq.wrapping_add(1);
                    (*id, *seq)
                }
                None => {
                    let name = ty.full_name();
                    let schema_id = match self.ros2.schemas.get(ty.name) {
                        Some(id) => *id,
                        None => {
                            let id = self.writer.add_schema(
                                &name,
                                ROS2_SCHEMA_ENCODING,
                                ty.ros2msg_schema().as_bytes(),
                            )?;
                            self.ros2.schemas.insert(ty.name, id);
                            id
                        }
                    };
                    let id = self.writer.add_channel(
                        schema_id,
                        &topic,
                        ROS2_MESSAGE_ENCODING,
                        &BTreeMap::new(),
                    )?;
                    self.ros2.channels.insert(topic, (id, 0));
                    (id, 0)
                }
            };
            self.writer.write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id,
                    sequence,
                    log_time,
                    publish_time: received_ns,
                },
                &bytes,
            )?;
            self.ros2.messages += 1;
        }
        Ok(())
    }

    /// Messages written to the ROS 2 view channels so far.
    pub fn ros2_messages(&self) -> u64 {
        self.ros2.messages
    }

    /// Messages recorded so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Writes the summary and footer; the file is complete only after this.
    pub fn finish(mut self) -> Result<u64, RecordingError> {
        self.writer.finish()?;
        Ok(self.messages)
    }
}

/// One recorded message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recorded {
    /// The key expression it was put on.
    pub key: String,
    /// Its header stamp (or receive time if it had no valid header), ns.
    pub log_time_ns: u64,
    /// When the recorder received it, Unix ns.
    pub received_ns: u64,
    /// The payload, as received.
    pub payload: Vec<u8>,
}

/// Every message of the recording at `path`, in file order (the order received).
pub fn read(path: &Path) -> Result<Vec<Recorded>, RecordingError> {
    let bytes = std::fs::read(path).map_err(|source| RecordingError::Io {
        path: path.display().to_string(),
        source,
    })?;
    read_bytes(&bytes)
}

/// [`read`] of a recording in memory.
pub fn read_bytes(bytes: &[u8]) -> Result<Vec<Recorded>, RecordingError> {
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(bytes)? {
        let m = m?;
        // The ROS 2 view of the CBOR channels (see the module docs): not replayed.
        if m.channel.message_encoding == ROS2_MESSAGE_ENCODING {
            continue;
        }
        if m.channel.message_encoding != MESSAGE_ENCODING
            && m.channel.message_encoding != JSON_MESSAGE_ENCODING
        {
            return Err(RecordingError::Encoding {
                topic: m.channel.topic.clone(),
                encoding: m.channel.message_encoding.clone(),
            });
        }
        out.push(Recorded {
            key: m.channel.topic.clone(),
            log_time_ns: m.log_time,
            received_ns: m.publish_time,
            payload: m.data.into_owned(),
        });
    }
    Ok(out)
}

/// The subscriber a recording reads: every key under `<namespace>/**`.
pub type NamespaceSubscriber =
    zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>;

/// Declares the recording's subscriber (so that a caller can have it in place before
/// anything it must not miss starts publishing).
pub async fn subscribe(
    session: &zenoh::Session,
    namespace: &str,
) -> Result<NamespaceSubscriber, NodeError> {
    session
        .declare_subscriber(format!("{namespace}/**"))
        .await
        .map_err(NodeError::zenoh)
}

/// Records every sample put under `<namespace>/**` that `session` receives until `stop`
/// completes or the subscription ends; `count` follows the messages recorded. Returns the
/// number recorded (the caller finishes the file).
pub async fn record<W: Write + Seek>(
    session: &zenoh::Session,
    namespace: &str,
    recorder: &mut Recorder<W>,
    count: Arc<AtomicU64>,
    stop: impl std::future::Future<Output = ()>,
) -> Result<u64, NodeError> {
    let sub = subscribe(session, namespace).await?;
    record_from(&sub, recorder, count, stop).await
}

/// [`record`] from a subscriber already declared ([`subscribe`]).
pub async fn record_from<W: Write + Seek>(
    sub: &NamespaceSubscriber,
    recorder: &mut Recorder<W>,
    count: Arc<AtomicU64>,
    stop: impl std::future::Future<Output = ()>,
) -> Result<u64, NodeError> {
    let clock = WallClock::new();
    tokio::pin!(stop);
    loop {
        tokio::select! {
            biased;
            s = sub.recv_async() => {
                let Ok(s) = s else { break };
                if s.kind() != SampleKind::Put {
                    continue;
                }
                let t = clock.now_ns();
                recorder.record(s.key_expr().as_str(), &s.payload().to_bytes(), t)?;
                count.store(recorder.messages(), Ordering::Relaxed);
            }
            () = &mut stop => break,
        }
    }
    Ok(recorder.messages())
}

/// When each message is due in a replay at `speed` (1: the recorded pace; `f64::INFINITY`:
/// no waiting), from the replay's start: the gaps between the receive times, divided by
/// the speed (a receive time earlier than the one before it counts as no gap).
pub fn replay_offsets(recorded: &[Recorded], speed: f64) -> Vec<Duration> {
    let first = recorded.first().map_or(0, |r| r.received_ns);
    let mut latest = first;
    recorded
        .iter()
        .map(|r| {
            latest = latest.max(r.received_ns);
            let ns = (latest - first) as f64 / speed;
            if ns.is_finite() {
                Duration::from_secs_f64(ns * 1e-9)
            } else {
                Duration::ZERO
            }
        })
        .collect()
}

/// The key of a recorded message in `namespace` (its first segment replaced), or as
/// recorded when `namespace` is `None`.
pub fn rebased(key: &str, namespace: Option<&str>) -> String {
    match (namespace, key.split_once('/')) {
        (Some(ns), Some((_, rest))) => format!("{ns}/{rest}"),
        (Some(ns), None) => ns.to_owned(),
        (None, _) => key.to_owned(),
    }
}

/// Publishes `recorded` on `session` at `speed` (see [`replay_offsets`]), each message on
/// its key (rebased into `namespace` if given), payload unchanged, until done or `stop`.
/// First waits up to `wait_for_subscribers` for every key to have a subscriber (a Zenoh
/// peer puts only where it knows one, so messages sent before would be lost to a
/// subscriber still being declared); keys nobody subscribes are replayed all the same.
/// Returns the number published.
pub async fn replay(
    session: &zenoh::Session,
    recorded: &[Recorded],
    speed: f64,
    namespace: Option<&str>,
    wait_for_subscribers: Duration,
    stop: impl std::future::Future<Output = ()>,
) -> Result<u64, NodeError> {
    let offsets = replay_offsets(recorded, speed);
    let mut publishers: HashMap<&str, zenoh::pubsub::Publisher<'_>> = HashMap::new();
    for r in recorded {
        if !publishers.contains_key(r.key.as_str()) {
            let p = session
                .declare_publisher(rebased(&r.key, namespace))
                .await
                .map_err(NodeError::zenoh)?;
            publishers.insert(r.key.as_str(), p);
        }
    }
    let until = tokio::time::Instant::now() + wait_for_subscribers;
    loop {
        let mut matched = 0;
        for p in publishers.values() {
            if p.matching_status()
                .await
                .map_err(NodeError::zenoh)?
                .matching()
            {
                matched += 1;
            }
        }
        if matched == publishers.len() || tokio::time::Instant::now() >= until {
            tracing::info!(
                keys = publishers.len(),
                with_subscribers = matched,
                "replaying"
            );
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let start = tokio::time::Instant::now();
    tokio::pin!(stop);
    let mut sent = 0u64;
    for (r, at) in recorded.iter().zip(offsets) {
        tokio::select! {
            biased;
            () = &mut stop => break,
            () = tokio::time::sleep_until(start + at) => {}
        }
        if let Some(p) = publishers.get(r.key.as_str()) {
            p.put(r.payload.clone()).await.map_err(NodeError::zenoh)?;
            sent += 1;
        }
    }
    Ok(sent)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use std::io::Cursor;

    use handguide_protocol::msg::{CmdSource, CmdVel};
    use handguide_protocol::{Header, NodeName};

    use super::*;

    fn cmd(seq: u64, stamp_ns: u64) -> Vec<u8> {
        let header = Header::new(NodeName::new("guide").unwrap(), seq, stamp_ns);
        codec::encode(&CmdVel {
            header,
            source: CmdSource::Guide,
            x_mps: 0.1 * seq as f64,
            y_mps: 0.0,
            yaw_radps: 0.0,
        })
        .unwrap()
    }

    #[test]
    fn a_recording_reads_back_the_same_messages_keys_and_times_in_order() {
        let msgs = [
            ("irl1/cmd_vel/guide", cmd(0, 5_000)),
            ("irl1/cmd_vel/teleop", vec![0xff, 0x00, 0x13]), // junk: no header
            ("irl1/cmd_vel/guide", cmd(1, 15_000)),
        ];
        let mut buf = Cursor::new(Vec::new());
        {
            let mut rec = Recorder::new(&mut buf).unwrap();
            for (i, (k, p)) in msgs.iter().enumerate() {
                rec.record(k, p, 1_000_000 + i as u64).unwrap();
            }
            assert_eq!(rec.finish().unwrap(), 3);
        }
        let back = read_bytes(buf.get_ref()).unwrap();
        let want: Vec<Recorded> = msgs
            .iter()
            .enumerate()
            .map(|(i, (k, p))| Recorded {
                key: (*k).to_owned(),
                // The header's stamp where there is a header, the receive time otherwise.
                log_time_ns: [5_000, 1_000_001, 15_000][i],
                received_ns: 1_000_000 + i as u64,
                payload: p.clone(),
            })
            .collect();
        assert_eq!(back, want);
    }

    #[test]
    fn bytes_that_are_not_a_recording_are_refused_with_an_error() {
        assert!(read_bytes(b"not an mcap file at all").is_err());
        let mut buf = Cursor::new(Vec::new());
        {
            let mut rec = Recorder::new(&mut buf).unwrap();
            rec.record("irl1/estop", &cmd(0, 1), 2).unwrap();
            rec.finish().unwrap();
        }
        let bytes = buf.into_inner();
        // Cut short: the messages before the cut may be read, but the stream ends in an error.
        let cut = &bytes[..bytes.len() / 2];
        assert!(
            read_bytes(cut).is_err(),
            "a truncated file read as complete"
        );
        let missing = Path::new("/nonexistent/dir/x.mcap");
        let e = read(missing).unwrap_err().to_string();
        assert!(e.contains("/nonexistent/dir/x.mcap"), "{e}");
    }

    #[test]
    fn a_replay_keeps_the_recorded_gaps_divided_by_its_speed() {
        let at = |ns: u64| Recorded {
            key: "irl1/x".into(),
            log_time_ns: 0,
            received_ns: ns,
            payload: Vec::new(),
        };
        let r = [
            at(1_000_000_000),
            at(1_010_000_000),
            at(1_005_000_000),
            at(1_030_000_000),
        ];
        let ms = |v: Vec<Duration>| v.iter().map(|d| d.as_micros()).collect::<Vec<_>>();
        assert_eq!(ms(replay_offsets(&r, 1.0)), [0, 10_000, 10_000, 30_000]);
        assert_eq!(ms(replay_offsets(&r, 10.0)), [0, 1_000, 1_000, 3_000]);
        assert_eq!(ms(replay_offsets(&r, f64::INFINITY)), [0, 0, 0, 0]);
        assert!(replay_offsets(&[], 1.0).is_empty());
    }

    #[test]
    fn a_replay_into_another_namespace_rebases_the_first_segment_only() {
        assert_eq!(
            rebased("irl1/torso/arm/left/joint_state", Some("replay")),
            "replay/torso/arm/left/joint_state"
        );
        assert_eq!(rebased("irl1/estop", None), "irl1/estop");
    }
}

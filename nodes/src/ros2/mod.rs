//! `handguide ros2`: the robot's state republished as ROS 2 topics the way rmw_zenoh (ROS 2's
//! Zenoh middleware) puts them on Zenoh, and a ROS 2 `cmd_vel` taken as one more command
//! source (docs/ROS2.md). No bridge process for the ROS 2 side to install: a ROS 2 system on
//! rmw_zenoh sees this node, its publishers and its subscription in `ros2 node list`,
//! `ros2 topic list -t` and `ros2 topic echo`, because it declares the same liveliness
//! tokens and puts the same key expressions, CDR payloads and attachments.
//!
//! The message forms, names, hashes and tokens are pure code in
//! `handguide_protocol::ros2`; this shell subscribes, converts, puts.

mod cmd;
mod config;

pub use cmd::{CmdForwarder, Refusal, Window};
pub use config::Ros2NodeConfig;

use std::sync::Arc;

use handguide_protocol::NodeName;
use handguide_protocol::codec;
use handguide_protocol::keys::KeySpace;
use handguide_protocol::msg::{
    ArmSide, ArmWrench, BaseState, CmdSource, CmdVel, JointState, SimClock,
};
use handguide_protocol::ros2::convert;
use handguide_protocol::ros2::msgs::RosMessage;
use handguide_protocol::ros2::rmw::{
    self, Attachment, DomainId, Endpoint, EntityKind, Qos, RosName, RosNode,
};
use handguide_protocol::ros2::types::{self, TypeDef};
use zenoh::liveliness::LivelinessToken;

use crate::clock::{Clock, ClockKind, SimClockFollower, WallClock};
use crate::io::{Counters, decode_counted};
use crate::runtime::{NodeError, Shutdown};
use crate::shell::NodeShell;
use handguide_cores::params::{ParamError, Params};
use handguide_protocol::msg::ParamValue;
use handguide_protocol::msg::diag::names::TX_DROPPED;

/// Counter names of the bridge (`<ns>/diag/<node>`).
pub mod counters {
    /// ROS 2 messages put, all topics.
    pub const ROS_PUT: &str = "ros2.put";
    /// `cmd_vel` messages turned into commands.
    pub const CMD_ACCEPTED: &str = "ros2.cmd_vel.accepted";
    /// `cmd_vel` payloads that are not a `geometry_msgs/Twist` in plain CDR, or come
    /// without rmw_zenoh's attachment.
    pub const CMD_MALFORMED: &str = "ros2.cmd_vel.malformed";
    /// `cmd_vel` samples of another type (`TwistStamped`, …).
    pub const CMD_WRONG_TYPE: &str = "ros2.cmd_vel.wrong_type";
    /// `cmd_vel` twists sent longer ago (or further ahead) than the freshness window, by
    /// their attachment's source time.
    pub const CMD_STALE: &str = "ros2.cmd_vel.stale";
    /// Arm messages whose side differs from their key's.
    pub const SIDE_MISMATCH: &str = "ros2.side_mismatch";
    /// `cmd_vel` messages refused: a non-planar component, a non-finite value, a speed
    /// beyond the protocol's bounds.
    pub const CMD_REFUSED: &str = "ros2.cmd_vel.refused";
    /// handguide messages that could not be converted (a joint count the robot
    /// description does not have).
    pub const CONVERT_FAILED: &str = "ros2.convert_failed";
}

/// The command source a ROS 2 `cmd_vel` drives the base as: below the person holding the
/// gamepad and the person pulling the arms, within the base's limits and watchdog.
pub const CMD_SOURCE: CmdSource = CmdSource::Nav;

/// One ROS 2 publisher: its Zenoh publisher, GID, sequence number and token.
struct RosPublisher {
    zpub: zenoh::pubsub::Publisher<'static>,
    gid: [u8; 16],
    seq: i64,
    _token: LivelinessToken,
}

impl RosPublisher {
    async fn put<M: RosMessage>(&mut self, m: &M, counters: &mut Counters) {
        self.seq += 1;
        let attachment = Attachment {
            sequence_number: self.seq,
            source_timestamp_ns: unix_ns(),
            source_gid: self.gid,
        };
        let ok = self
            .zpub
            .put(m.to_cdr())
            .attachment(attachment.encode().to_vec())
            .await
            .is_ok();
        counters.incr(if ok {
            counters::ROS_PUT
        } else {
            handguide_protocol::msg::diag::names::TX_DROPPED
        });
    }
}

/// The subscriber of the `cmd_vel` topic.
type CmdSubscriber =
    zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>;

/// Counts `counter` and logs `why` as a warning on the 1st, 2nd, 4th, 8th, … time: what a
/// peer sends cannot flood the log, and the counter has every one.
fn warn_counted(counters: &mut Counters, counter: &'static str, why: &dyn std::fmt::Display) {
    counters.incr(counter);
    let n = counters.get(counter);
    if n.is_power_of_two() {
        tracing::warn!(counter, times = n, "{why}");
    }
}

/// Whether an arm message's side is its key's (`<ns>/torso/arm/<side>/…`); a mismatch is
/// counted and the message dropped.
fn side_matches(key: &str, side: ArmSide, counters: &mut Counters) -> bool {
    let ok = key.rsplit('/').nth(1) == Some(side.as_str());
    if !ok {
        warn_counted(
            counters,
            counters::SIDE_MISMATCH,
            &format!("{key}: a {side} arm's message, dropped"),
        );
    }
    ok
}

/// The bridge's parameters (`<ns>/param/ros2`): what it was started with, read-only.
struct BridgeParams {
    domain: u32,
    namespace: String,
    accept_cmd_vel: bool,
}

impl Params for BridgeParams {
    fn param_names(&self) -> Vec<String> {
        ["ros2.domain_id", "ros2.namespace", "ros2.accept_cmd_vel"]
            .map(str::to_owned)
            .to_vec()
    }

    fn get_param(&self, name: &str) -> Option<ParamValue> {
        Some(match name {
            "ros2.domain_id" => ParamValue::F64(f64::from(self.domain)),
            "ros2.namespace" => ParamValue::Text(self.namespace.clone()),
            "ros2.accept_cmd_vel" => ParamValue::Bool(self.accept_cmd_vel),
            _ => return None,
        })
    }

    fn set_param(&mut self, name: &str, _value: &ParamValue) -> Result<(), ParamError> {
        match self.get_param(name) {
            Some(_) => Err(ParamError::Refused(format!(
                "`{name}` is read-only: set it in the bridge's config and restart it"
            ))),
            None => Err(ParamError::Unknown(name.to_owned())),
        }
    }
}

/// The source timestamp of an attachment: wall time, as rmw_zenoh writes it.
fn unix_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}

/// The ROS 2 topics, relative to the ROS namespace (docs/ROS2.md, "Topics").
pub mod topics {
    /// `nav_msgs/Odometry` of the base.
    pub const ODOM: &str = "odom";
    /// `geometry_msgs/TwistStamped`: the base's measured twist.
    pub const BASE_TWIST: &str = "base/twist";
    /// `tf2_msgs/TFMessage`: odometry frame → base frame.
    pub const TF: &str = "tf";
    /// `sensor_msgs/JointState` of an arm: `left_arm/joint_states`, `right_arm/…`.
    pub const JOINT_STATES: &str = "joint_states";
    /// `geometry_msgs/WrenchStamped` of an arm's estimated hand force: `left_arm/wrench`.
    pub const WRENCH: &str = "wrench";
    /// `geometry_msgs/Twist` commands in.
    pub const CMD_VEL: &str = "cmd_vel";
}

/// What the bridge did, for the caller's log and tests.
#[derive(Debug, Clone, Default)]
pub struct Ros2Exit {
    /// Every counter.
    pub counters: Vec<(String, u64)>,
}

/// The topic names of one run, resolved against the ROS namespace.
#[derive(Debug, Clone)]
pub struct Ros2Names {
    /// Domain.
    pub domain: DomainId,
    /// The node's namespace.
    pub namespace: RosName,
    /// The node's name.
    pub node: String,
}

impl Ros2Names {
    /// `relative` under the namespace.
    pub fn topic(&self, relative: &str) -> Result<RosName, NodeError> {
        self.namespace
            .join(relative)
            .map_err(|e| NodeError::Config(e.to_string()))
    }

    /// The data key of `relative` for `ty`.
    pub fn key(&self, relative: &str, ty: &TypeDef) -> Result<String, NodeError> {
        Ok(rmw::topic_key(self.domain, &self.topic(relative)?, ty))
    }
}

fn side_prefix(side: ArmSide) -> String {
    format!("{}_arm/", side.as_str())
}

/// Runs the bridge on `session` until `shutdown`.
pub async fn run_ros2_node(
    config: Ros2NodeConfig,
    session: zenoh::Session,
    mut shutdown: Shutdown,
) -> Result<Ros2Exit, NodeError> {
    let names = config.names()?;
    let frames = config.frames()?;
    let robot = crate::params::load_robot(config.robot.as_deref())?;
    let joint_names = [
        convert::joint_names(&robot, ArmSide::Left),
        convert::joint_names(&robot, ArmSide::Right),
    ];
    let keys = KeySpace::new(&config.namespace).map_err(|e| NodeError::Config(e.to_string()))?;
    let mut shell = NodeShell::open(
        &session,
        &config.namespace,
        &config.node,
        std::time::Duration::from_millis(10),
        config.diag_period_ms,
    )
    .await?;
    let follower = SimClockFollower::new();
    let clock: Arc<dyn Clock> = match config.clock {
        ClockKind::Wall => Arc::new(WallClock::new()),
        ClockKind::Sim => Arc::new(follower.clone()),
    };

    // The ROS node and its entities: ids from one counter, as rmw_zenoh numbers them.
    let node = RosNode {
        domain: names.domain,
        zid: session.zid().to_string(),
        node_id: 0,
        namespace: names.namespace.clone(),
        name: names.node.clone(),
    };
    let z = NodeError::zenoh;
    let node_token = session
        .liveliness()
        .declare_token(node.node_token())
        .await
        .map_err(z)?;
    let mut next_id = 1;
    let mut declare =
        async |relative: String, ty: &'static TypeDef| -> Result<RosPublisher, NodeError> {
            let topic = names.topic(&relative)?;
            let endpoint = Endpoint {
                kind: EntityKind::Publisher,
                entity_id: next_id,
                topic: &topic,
                ty,
                qos: Qos::reliable(config.qos_depth),
            };
            next_id += 1;
            let token_key = node.endpoint_token(&endpoint);
            let zpub = session
                .declare_publisher(rmw::topic_key(names.domain, &topic, ty))
                .await
                .map_err(z)?;
            let token = session
                .liveliness()
                .declare_token(token_key.clone())
                .await
                .map_err(z)?;
            Ok(RosPublisher {
                zpub,
                gid: rmw::gid_of_token(&token_key),
                seq: 0,
                _token: token,
            })
        };
    let mut odom = declare(topics::ODOM.into(), &types::ODOMETRY).await?;
    let mut base_twist = declare(topics::BASE_TWIST.into(), &types::TWIST_STAMPED).await?;
    let mut tf = declare(topics::TF.into(), &types::TF_MESSAGE).await?;
    let mut joints = [
        declare(
            side_prefix(ArmSide::Left) + topics::JOINT_STATES,
            &types::JOINT_STATE,
        )
        .await?,
        declare(
            side_prefix(ArmSide::Right) + topics::JOINT_STATES,
            &types::JOINT_STATE,
        )
        .await?,
    ];
    let mut wrenches = [
        declare(
            side_prefix(ArmSide::Left) + topics::WRENCH,
            &types::WRENCH_STAMPED,
        )
        .await?,
        declare(
            side_prefix(ArmSide::Right) + topics::WRENCH,
            &types::WRENCH_STAMPED,
        )
        .await?,
    ];

    // cmd_vel in: only when the configuration says so (docs/ROS2.md, "Driving"). The
    // subscriber takes every type on the topic (the wrong ones are counted, not lost
    // silently); the token goes last, once the route exists (as rmw_zenoh orders it), so a
    // ROS 2 publisher that waits for a match does not publish into nothing.
    let cmd_in = if config.accept_cmd_vel {
        let topic = names.topic(topics::CMD_VEL)?;
        let sub = session
            .declare_subscriber(rmw::topic_key_any_type(names.domain, &topic))
            .await
            .map_err(z)?;
        let out = session
            .declare_publisher(keys.cmd_vel(CMD_SOURCE))
            .await
            .map_err(z)?;
        let endpoint = Endpoint {
            kind: EntityKind::Subscription,
            entity_id: next_id,
            topic: &topic,
            ty: &types::TWIST,
            qos: Qos::reliable(config.qos_depth),
        };
        let token = session
            .liveliness()
            .declare_token(node.endpoint_token(&endpoint))
            .await
            .map_err(z)?;
        Some((sub, out, token))
    } else {
        None
    };
    let node_name = NodeName::new(&config.node).map_err(|e| NodeError::Config(e.to_string()))?;
    let window = match config.clock {
        ClockKind::Wall => Some(cmd::Window {
            max_age_ns: config.cmd_max_age_ms * 1_000_000,
            max_future_ns: config.cmd_max_future_ms * 1_000_000,
        }),
        ClockKind::Sim => None,
    };
    let mut forwarder = cmd::CmdForwarder::new(CMD_SOURCE, node_name, window);
    let mut params = BridgeParams {
        domain: names.domain.get(),
        namespace: names.namespace.to_string(),
        accept_cmd_vel: config.accept_cmd_vel,
    };

    let base_sub = session
        .declare_subscriber(keys.base_state())
        .await
        .map_err(z)?;
    let joint_sub = session
        .declare_subscriber(format!("{}/torso/arm/*/joint_state", keys.namespace()))
        .await
        .map_err(z)?;
    let wrench_sub = session
        .declare_subscriber(format!("{}/torso/arm/*/wrench", keys.namespace()))
        .await
        .map_err(z)?;
    let clock_sub = session
        .declare_subscriber(keys.sim_clock())
        .await
        .map_err(z)?;
    tracing::info!(
        node = %names.node,
        namespace = %names.namespace,
        domain = names.domain.get(),
        cmd_vel = config.accept_cmd_vel,
        "ROS 2 bridge up"
    );
    let mut counters = Counters::default();
    let mut diag_timer = tokio::time::interval(std::time::Duration::from_millis(
        config.diag_period_ms.max(10),
    ));
    let cmd_recv = async |c: &Option<(
        CmdSubscriber,
        zenoh::pubsub::Publisher<'static>,
        LivelinessToken,
    )>| {
        match c {
            Some((sub, _, _)) => sub.recv_async().await.ok(),
            None => std::future::pending().await,
        }
    };
    let ended = |what: &str| {
        tracing::warn!(
            subscription = what,
            "subscription ended: the session closed"
        )
    };
    loop {
        tokio::select! {
            _ = shutdown.wait() => break,
            _ = diag_timer.tick() => {
                shell.publish_diag(&counters, &[], clock.now_ns()).await;
            }
            q = shell.params.recv() => {
                let Some(q) = q else { ended("param"); break };
                shell.params.serve(q, &mut params, clock.now_ns()).await;
            }
            s = clock_sub.recv_async() => {
                let Ok(s) = s else { ended("sim/clock"); break };
                if let Some(m) = decode_counted::<SimClock>(&s.payload().to_bytes(), &mut counters) {
                    follower.observe(&m);
                }
            }
            s = base_sub.recv_async() => {
                let Ok(s) = s else { ended("base/state"); break };
                if let Some(m) = decode_counted::<BaseState>(&s.payload().to_bytes(), &mut counters) {
                    odom.put(&convert::odometry(&m, &frames), &mut counters).await;
                    base_twist.put(&convert::twist_stamped(&m, &frames), &mut counters).await;
                    tf.put(&convert::tf(&m, &frames), &mut counters).await;
                }
            }
            s = joint_sub.recv_async() => {
                let Ok(s) = s else { ended("joint_state"); break };
                if let Some(m) = decode_counted::<JointState>(&s.payload().to_bytes(), &mut counters)
                    && side_matches(s.key_expr().as_str(), m.side, &mut counters)
                {
                    let i = m.side as usize;
                    match convert::joint_state(&m, &joint_names[i]) {
                        Ok(r) => joints[i].put(&r, &mut counters).await,
                        Err(e) => warn_counted(&mut counters, counters::CONVERT_FAILED, &e),
                    }
                }
            }
            s = wrench_sub.recv_async() => {
                let Ok(s) = s else { ended("wrench"); break };
                if let Some(m) = decode_counted::<ArmWrench>(&s.payload().to_bytes(), &mut counters)
                    && side_matches(s.key_expr().as_str(), m.side, &mut counters)
                {
                    wrenches[m.side as usize].put(&convert::wrench(&m, &frames), &mut counters).await;
                }
            }
            s = cmd_recv(&cmd_in) => {
                let Some(s) = s else { ended("cmd_vel"); break };
                let Some((_, out, _)) = &cmd_in else { continue };
                let key = s.key_expr().as_str();
                let type_chunk = key.rsplit('/').nth(1).unwrap_or("");
                let attachment = s.attachment().map(|a| a.to_bytes());
                match forwarder.forward(
                    type_chunk,
                    &s.payload().to_bytes(),
                    attachment.as_deref(),
                    clock.now_ns(),
                ) {
                    Ok(cmd) => match codec::encode::<CmdVel>(&cmd) {
                        Ok(bytes) => {
                            let ok = out.put(bytes).await.is_ok();
                            counters.incr(if ok { counters::CMD_ACCEPTED } else { TX_DROPPED });
                        }
                        Err(e) => warn_counted(&mut counters, counters::CMD_REFUSED, &e),
                    },
                    Err(refusal) => warn_counted(&mut counters, refusal.counter(), &refusal),
                }
            }
        }
    }
    let all = shell.finish(&counters, clock.now_ns()).await;
    let _ = node_token.undeclare().await;
    Ok(Ros2Exit { counters: all })
}

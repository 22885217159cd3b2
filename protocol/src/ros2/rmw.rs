//! How rmw_zenoh (ROS 2's Zenoh middleware) names things on Zenoh, so ROS 2 tools see
//! handguide's topics as ROS 2 topics: the data key expressions, the liveliness tokens its
//! graph discovery reads, the QoS string inside them, and the attachment every sample
//! carries. As specified by rmw_zenoh's `docs/design.md` (Jazzy ≥ 0.2.4, Kilted, Rolling);
//! docs/ROS2.md lists each key handguide declares.

use super::types::TypeDef;

/// Why a ROS name, domain or attachment was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RosNameError {
    /// A namespace, node or topic name that ROS 2 would refuse.
    #[error(
        "ROS name {name:?}: {why} (tokens of letters, digits and '_', not starting with a \
         digit, joined by '/')"
    )]
    Name {
        /// The refused name.
        name: String,
        /// What is wrong.
        why: &'static str,
    },
    /// A domain id outside 0..=232.
    #[error("ROS domain id {0}: must be 0..=232")]
    Domain(u32),
    /// An attachment that is not rmw_zenoh's 33 bytes.
    #[error("rmw_zenoh attachment: {0}")]
    Attachment(&'static str),
}

/// A ROS domain id (`ROS_DOMAIN_ID`, 0 by default; DDS allows 0..=232).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DomainId(u32);

impl DomainId {
    /// A checked domain id.
    pub fn new(id: u32) -> Result<Self, RosNameError> {
        if id <= 232 {
            Ok(DomainId(id))
        } else {
            Err(RosNameError::Domain(id))
        }
    }

    /// The number.
    pub fn get(self) -> u32 {
        self.0
    }
}

fn check_token(name: &str, token: &str) -> Result<(), RosNameError> {
    let bad = |why| {
        Err(RosNameError::Name {
            name: name.to_owned(),
            why,
        })
    };
    match token.bytes().next() {
        None => return bad("empty token"),
        Some(b) if b.is_ascii_digit() => return bad("token starts with a digit"),
        _ => {}
    }
    if !token
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b == b'_')
    {
        return bad("a character outside [A-Za-z0-9_]");
    }
    if token.contains("__") {
        return bad("'__' is reserved");
    }
    Ok(())
}

/// A fully qualified ROS name: `/` (the root namespace), `/irl1`, `/irl1/odom`.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct RosName(String);

impl RosName {
    /// The root namespace `/`.
    pub fn root() -> Self {
        RosName("/".to_owned())
    }

    /// A namespace or topic given absolute (`/irl1`) or relative (`irl1`, meaning
    /// `/irl1`); `/` and the empty string are the root.
    pub fn new(name: &str) -> Result<Self, RosNameError> {
        let body = name.strip_prefix('/').unwrap_or(name);
        if body.is_empty() {
            return Ok(Self::root());
        }
        for token in body.split('/') {
            check_token(name, token)?;
        }
        Ok(RosName(format!("/{body}")))
    }

    /// `relative` (one or more tokens) under this name: `/irl1` + `odom` → `/irl1/odom`.
    pub fn join(&self, relative: &str) -> Result<Self, RosNameError> {
        for token in relative.split('/') {
            check_token(relative, token)?;
        }
        Ok(RosName(if self.0 == "/" {
            format!("/{relative}")
        } else {
            format!("{}/{relative}", self.0)
        }))
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// With every `/` replaced by `%`, as liveliness tokens write names (`/` → `%`,
    /// `/irl1/odom` → `%irl1%odom`).
    pub fn mangled(&self) -> String {
        self.0.replace('/', "%")
    }
}

impl std::fmt::Display for RosName {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// A ROS node name (one token).
pub fn check_node_name(name: &str) -> Result<(), RosNameError> {
    check_token(name, name)
}

/// The data key expression of a topic: `<domain>/<topic without its leading slash>/<DDS type
/// name>/<type hash>`, e.g. `0/odom/nav_msgs::msg::dds_::Odometry_/RIHS01_3cc9…`.
pub fn topic_key(domain: DomainId, topic: &RosName, ty: &TypeDef) -> String {
    format!(
        "{}/{}/{}/{}",
        domain.0,
        topic.as_str().trim_start_matches('/'),
        ty.dds_name(),
        ty.type_hash()
    )
}

/// The key expression that matches a topic of a type whatever the hash: for subscribing to
/// publishers of other distributions (Humble's rmw_zenoh writes `TypeHashNotSupported`).
pub fn topic_key_any_hash(domain: DomainId, topic: &RosName, ty: &TypeDef) -> String {
    format!(
        "{}/{}/{}/*",
        domain.0,
        topic.as_str().trim_start_matches('/'),
        ty.dds_name()
    )
}

/// The key expression that matches every type and hash on a topic
/// (`<domain>/<topic>/*/*`): for a subscriber that counts the types it cannot take.
pub fn topic_key_any_type(domain: DomainId, topic: &RosName) -> String {
    format!(
        "{}/{}/*/*",
        domain.0,
        topic.as_str().trim_start_matches('/')
    )
}

/// Reliability of an entity.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reliability {
    /// Reliable (rmw_zenoh's default).
    Reliable,
    /// Best effort.
    BestEffort,
}

/// The QoS an entity advertises in its liveliness token. Durability is always volatile (no
/// history is kept for late joiners) and deadline, lifespan and liveliness are rmw_zenoh's
/// defaults.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    /// Reliability.
    pub reliability: Reliability,
    /// History depth (keep last).
    pub depth: u32,
}

/// rmw_zenoh's default history depth: not written in a token.
const DEFAULT_DEPTH: u32 = 42;

impl Qos {
    /// Reliable, keep last `depth`.
    pub fn reliable(depth: u32) -> Self {
        Qos {
            reliability: Reliability::Reliable,
            depth,
        }
    }

    /// rmw_zenoh's compact form: each field empty when it is rmw_zenoh's default,
    /// `<rel>:<dur>:<hist>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:<liveliness>,<lease s>,<ns>`;
    /// reliable depth 10 is `::,10:,:,:,,`.
    pub fn keyexpr(&self) -> String {
        let rel = match self.reliability {
            Reliability::Reliable => "",
            Reliability::BestEffort => "2",
        };
        let depth = if self.depth == DEFAULT_DEPTH || self.depth == 0 {
            String::new()
        } else {
            self.depth.to_string()
        };
        format!("{rel}::,{depth}:,:,:,,")
    }
}

/// What an entity is, in a token.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EntityKind {
    /// A message publisher (`MP`).
    Publisher,
    /// A message subscription (`MS`).
    Subscription,
}

/// The identity of one ROS node on a Zenoh session, and the tokens of its entities.
#[derive(Debug, Clone)]
pub struct RosNode {
    /// Domain.
    pub domain: DomainId,
    /// The Zenoh session id (`session.zid().to_string()`).
    pub zid: String,
    /// The node's id within the session.
    pub node_id: u32,
    /// The node's namespace.
    pub namespace: RosName,
    /// The node's name.
    pub name: String,
}

/// A topic endpoint of a [`RosNode`].
#[derive(Debug, Clone, Copy)]
pub struct Endpoint<'a> {
    /// Publisher or subscription.
    pub kind: EntityKind,
    /// Entity id, unique within the session.
    pub entity_id: u32,
    /// Topic.
    pub topic: &'a RosName,
    /// Message type.
    pub ty: &'static TypeDef,
    /// QoS.
    pub qos: Qos,
}

impl RosNode {
    /// The node's liveliness token:
    /// `@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<namespace>/<name>` (enclave `%`).
    pub fn node_token(&self) -> String {
        format!(
            "@ros2_lv/{}/{}/{nid}/{nid}/NN/%/{}/{}",
            self.domain.0,
            self.zid,
            self.namespace.mangled(),
            self.name,
            nid = self.node_id,
        )
    }

    /// An endpoint's liveliness token: the node's fields, the entity id and kind, then
    /// `<topic mangled>/<DDS type>/<hash>/<qos>`.
    pub fn endpoint_token(&self, e: &Endpoint<'_>) -> String {
        let kind = match e.kind {
            EntityKind::Publisher => "MP",
            EntityKind::Subscription => "MS",
        };
        format!(
            "@ros2_lv/{}/{}/{}/{}/{kind}/%/{}/{}/{}/{}/{}/{}",
            self.domain.0,
            self.zid,
            self.node_id,
            e.entity_id,
            self.namespace.mangled(),
            self.name,
            e.topic.mangled(),
            e.ty.dds_name(),
            e.ty.type_hash(),
            e.qos.keyexpr(),
        )
    }
}

/// An entity's 16-byte GID as rmw_zenoh derives it: XXH3-128 of its liveliness token, low
/// half then high half, little-endian.
pub fn gid_of_token(token: &str) -> [u8; 16] {
    let h = xxhash_rust::xxh3::xxh3_128(token.as_bytes());
    let mut gid = [0u8; 16];
    gid[..8].copy_from_slice(&(h as u64).to_le_bytes());
    gid[8..].copy_from_slice(&((h >> 64) as u64).to_le_bytes());
    gid
}

/// The attachment rmw_zenoh puts on (and requires of) every sample: the publisher's
/// sequence number (from 1), the source timestamp (Unix ns) and the publisher's GID, in
/// zenoh-ext's serialization: `i64` LE, `i64` LE, the length 16 as a LEB128 byte, 16 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Attachment {
    /// Per-publisher sequence number, from 1.
    pub sequence_number: i64,
    /// Source timestamp, ns since the Unix epoch.
    pub source_timestamp_ns: i64,
    /// The publisher's GID.
    pub source_gid: [u8; 16],
}

/// Length of an encoded [`Attachment`].
pub const ATTACHMENT_LEN: usize = 33;

impl Attachment {
    /// The 33 bytes.
    pub fn encode(&self) -> [u8; ATTACHMENT_LEN] {
        let mut b = [0u8; ATTACHMENT_LEN];
        b[..8].copy_from_slice(&self.sequence_number.to_le_bytes());
        b[8..16].copy_from_slice(&self.source_timestamp_ns.to_le_bytes());
        b[16] = 16;
        b[17..].copy_from_slice(&self.source_gid);
        b
    }

    /// Reads one, refusing any other length or GID size.
    pub fn decode(b: &[u8]) -> Result<Self, RosNameError> {
        let b: &[u8; ATTACHMENT_LEN] = b
            .try_into()
            .map_err(|_| RosNameError::Attachment("not 33 bytes"))?;
        if b[16] != 16 {
            return Err(RosNameError::Attachment("GID length is not 16"));
        }
        let mut seq = [0u8; 8];
        seq.copy_from_slice(&b[..8]);
        let mut ts = [0u8; 8];
        ts.copy_from_slice(&b[8..16]);
        let mut source_gid = [0u8; 16];
        source_gid.copy_from_slice(&b[17..]);
        Ok(Attachment {
            sequence_number: i64::from_le_bytes(seq),
            source_timestamp_ns: i64::from_le_bytes(ts),
            source_gid,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros2::types;

    #[test]
    fn key_expressions_and_tokens_are_the_design_documents() {
        // docs/design.md of rmw_zenoh: `chatter` in the root namespace and under `/robot1`.
        let d0 = DomainId::new(0).unwrap();
        let odom = RosName::new("/odom").unwrap();
        assert_eq!(
            topic_key(d0, &odom, &types::ODOMETRY),
            "0/odom/nav_msgs::msg::dds_::Odometry_/\
             RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0"
        );
        let ns = RosName::new("robot1").unwrap();
        let t = ns.join("cmd_vel").unwrap();
        assert_eq!(t.as_str(), "/robot1/cmd_vel");
        assert!(topic_key(d0, &t, &types::TWIST).starts_with("0/robot1/cmd_vel/geometry_msgs"));
        assert_eq!(
            topic_key_any_hash(d0, &t, &types::TWIST),
            "0/robot1/cmd_vel/geometry_msgs::msg::dds_::Twist_/*"
        );
        assert_eq!(topic_key_any_type(d0, &t), "0/robot1/cmd_vel/*/*");
        // The design document's listener node and its subscription (domain 2, zid as given).
        let node = RosNode {
            domain: DomainId::new(2).unwrap(),
            zid: "aac3178e146ba6f1fc6e6a4085e77f21".into(),
            node_id: 0,
            namespace: RosName::root(),
            name: "listener".into(),
        };
        assert_eq!(
            node.node_token(),
            "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
        );
        let cmd = RosName::new("/cmd_vel").unwrap();
        assert_eq!(
            node.endpoint_token(&Endpoint {
                kind: EntityKind::Subscription,
                entity_id: 10,
                topic: &cmd,
                ty: &types::TWIST,
                qos: Qos::reliable(10),
            }),
            "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%cmd_vel/\
             geometry_msgs::msg::dds_::Twist_/\
             RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a/::,10:,:,:,,"
        );
        assert_eq!(RosName::new("/a/b").unwrap().mangled(), "%a%b");
    }

    #[test]
    fn qos_strings_are_rmw_zenohs_compact_form() {
        // Examples captured from a Jazzy system (docs/ROS2.md).
        assert_eq!(Qos::reliable(10).keyexpr(), "::,10:,:,:,,");
        assert_eq!(Qos::reliable(100).keyexpr(), "::,100:,:,:,,");
        assert_eq!(Qos::reliable(42).keyexpr(), "::,:,:,:,,");
        let be = Qos {
            reliability: Reliability::BestEffort,
            depth: 5,
        };
        assert_eq!(be.keyexpr(), "2::,5:,:,:,,");
    }

    #[test]
    fn bad_names_are_refused_with_the_reason() {
        for bad in ["/a//b", "/1abc", "/a b", "/a/b/", "/a__b", "robot-1"] {
            assert!(RosName::new(bad).is_err(), "{bad}");
        }
        assert_eq!(RosName::new("").unwrap(), RosName::root());
        assert!(RosName::root().join("x/").is_err());
        assert!(check_node_name("handguide_bridge").is_ok());
        assert!(check_node_name("a/b").is_err());
        assert_eq!(DomainId::new(233), Err(RosNameError::Domain(233)));
    }

    #[test]
    fn attachments_are_zenoh_ext_serialised_and_checked() {
        let a = Attachment {
            sequence_number: 1,
            source_timestamp_ns: 1_700_000_000_123_456_789,
            source_gid: std::array::from_fn(|i| i as u8),
        };
        let b = a.encode();
        let expect: Vec<u8> = [1u8, 0, 0, 0, 0, 0, 0, 0]
            .into_iter()
            .chain([0x15, 0xcd, 0x85, 0x3d, 0xfe, 0x9c, 0x97, 0x17])
            .chain([0x10])
            .chain(0u8..16)
            .collect();
        assert_eq!(b.as_slice(), expect.as_slice());
        assert_eq!(Attachment::decode(&b), Ok(a));
        assert!(Attachment::decode(&b[..32]).is_err());
        let mut bad = b;
        bad[16] = 24;
        assert!(Attachment::decode(&bad).is_err());
        // XXH3-128 of the empty input (the reference implementation's test vector) and the
        // GID's byte order.
        let gid = gid_of_token("");
        let h: u128 = 0x99aa06d3014798d86001c324468d497f;
        assert_eq!(gid[..8], (h as u64).to_le_bytes());
        assert_eq!(gid[8..], ((h >> 64) as u64).to_le_bytes());
    }
}

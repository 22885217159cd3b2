//! The ROS 2 bridge's configuration file (`deploy/nodes/ros2.toml`).

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::Ros2Names;
use crate::clock::ClockKind;
use crate::params::load_toml;
use crate::runtime::NodeError;
use handguide_protocol::keys::KeySpace;
use handguide_protocol::ros2::convert::Frames;
use handguide_protocol::ros2::rmw::{DomainId, RosName, check_node_name};

/// Everything in a ROS 2 bridge config file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Ros2NodeConfig {
    /// Zenoh key namespace of the robot (handguide's side).
    pub namespace: String,
    /// handguide node name (diagnostics, liveliness).
    pub node: String,
    /// Robot description file (the joint names); absent: the built-in IRL-1.
    pub robot: Option<PathBuf>,
    /// Zenoh JSON5 config file (the `--zenoh-config` flag overrides it).
    pub zenoh: Option<PathBuf>,
    /// Wall clock (the robot) or the simulator's `<ns>/sim/clock` (the stamps of the
    /// commands it forwards must be on the base's clock).
    pub clock: ClockKind,
    /// `ROS_DOMAIN_ID` (0..=232).
    pub ros_domain_id: u32,
    /// ROS namespace of the node and its topics (`/` or `/irl1`).
    pub ros_namespace: String,
    /// ROS node name.
    pub ros_node: String,
    /// TF frame of the odometry.
    pub odom_frame: String,
    /// TF frame of the base `{B}`.
    pub base_frame: String,
    /// History depth advertised in the QoS of every endpoint (reliable, volatile).
    pub qos_depth: u32,
    /// Subscribe to `cmd_vel` and forward it as the `nav` command source. Off by default:
    /// driving the robot from ROS 2 is a decision, and the base's access control must allow
    /// this host's identity to put `<ns>/cmd_vel/nav` as well (docs/ROS2.md, "Driving").
    pub accept_cmd_vel: bool,
    /// A `cmd_vel` twist sent (its attachment's source time) longer ago than this is
    /// refused, ms (wall clock only; 1..=100, the base's own limit is its `max_age_ms`).
    pub cmd_max_age_ms: u64,
    /// A `cmd_vel` twist sent further ahead of this host's clock than this is refused, ms
    /// (wall clock only; ≤ 100).
    pub cmd_max_future_ms: u64,
    /// Diagnostics period, ms.
    pub diag_period_ms: u64,
}

impl Default for Ros2NodeConfig {
    fn default() -> Self {
        Ros2NodeConfig {
            namespace: "irl1".into(),
            node: "ros2".into(),
            robot: None,
            zenoh: None,
            clock: ClockKind::Wall,
            ros_domain_id: 0,
            ros_namespace: "/".into(),
            ros_node: "handguide".into(),
            odom_frame: "odom".into(),
            base_frame: "base_link".into(),
            qos_depth: 10,
            accept_cmd_vel: false,
            cmd_max_age_ms: 100,
            cmd_max_future_ms: 20,
            diag_period_ms: 1000,
        }
    }
}

fn cfg(field: &str, e: impl std::fmt::Display) -> NodeError {
    NodeError::Config(format!("`{field}`: {e}"))
}

impl Ros2NodeConfig {
    /// Reads and validates a config file.
    pub fn load(path: &Path) -> Result<Self, NodeError> {
        let c: Ros2NodeConfig = load_toml(path)?;
        c.validate()?;
        Ok(c)
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), NodeError> {
        KeySpace::new(&self.namespace).map_err(|e| cfg("namespace", e))?;
        handguide_protocol::NodeName::new(&self.node).map_err(|e| cfg("node", e))?;
        self.names()?;
        self.frames()?;
        if !(1..=100).contains(&self.cmd_max_age_ms) {
            return Err(cfg(
                "cmd_max_age_ms",
                format!("{} must be in 1..=100", self.cmd_max_age_ms),
            ));
        }
        if self.cmd_max_future_ms > 100 {
            return Err(cfg(
                "cmd_max_future_ms",
                format!("{} must be at most 100", self.cmd_max_future_ms),
            ));
        }
        if !(1..=10_000).contains(&self.qos_depth) {
            return Err(cfg(
                "qos_depth",
                format!("{} must be in 1..=10000", self.qos_depth),
            ));
        }
        Ok(())
    }

    /// The ROS names.
    pub fn names(&self) -> Result<Ros2Names, NodeError> {
        check_node_name(&self.ros_node).map_err(|e| cfg("ros_node", e))?;
        Ok(Ros2Names {
            domain: DomainId::new(self.ros_domain_id).map_err(|e| cfg("ros_domain_id", e))?,
            namespace: RosName::new(&self.ros_namespace).map_err(|e| cfg("ros_namespace", e))?,
            node: self.ros_node.clone(),
        })
    }

    /// The TF frames.
    pub fn frames(&self) -> Result<Frames, NodeError> {
        Frames::new(&self.odom_frame, &self.base_frame).map_err(|e| cfg("odom_frame/base_frame", e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_deployed_config_loads_and_bad_fields_are_named() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let c = Ros2NodeConfig::load(&root.join("deploy/nodes/ros2.toml")).unwrap();
        assert!(!c.accept_cmd_vel);
        for (field, bad) in [
            (
                "ros_domain_id",
                Ros2NodeConfig {
                    ros_domain_id: 300,
                    ..c.clone()
                },
            ),
            (
                "ros_namespace",
                Ros2NodeConfig {
                    ros_namespace: "/a//b".into(),
                    ..c.clone()
                },
            ),
            (
                "ros_node",
                Ros2NodeConfig {
                    ros_node: "my-node".into(),
                    ..c.clone()
                },
            ),
            (
                "odom_frame",
                Ros2NodeConfig {
                    odom_frame: "/odom".into(),
                    ..c.clone()
                },
            ),
            (
                "qos_depth",
                Ros2NodeConfig {
                    qos_depth: 0,
                    ..c.clone()
                },
            ),
            (
                "namespace",
                Ros2NodeConfig {
                    namespace: "a/b".into(),
                    ..c.clone()
                },
            ),
        ] {
            let e = bad.validate().unwrap_err().to_string();
            assert!(e.contains(field), "{field}: {e}");
        }
    }
}

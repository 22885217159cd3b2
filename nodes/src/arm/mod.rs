//! The arm node: both arms' joint modules on the torso's CAN bus, joint impedance with
//! gravity compensation, and each arm's joint state for the guide node.
//!
//! One node drives both arms: the torso has one CAN host id ([`TORSO_HOST`]) with one
//! heartbeat and one exchange schedule (the protocol's 200 Hz budget counts two hosts, not
//! three), and one process keeps the two arms' commands in the same exchange. `arms` in the
//! config restricts it to one arm for bench work.
//!
//! - the pure logic, [`ArmCore`] and its loop body [`ArmLoop`] (`handguide_cores::arm`):
//!   staleness, safe state, schedule, parameters.
//! - [`config`]: the node's config file.
//! - [`node`]: the thin async shell over Zenoh and a [`CanBackend`](crate::can_backend::CanBackend).
//!
//! [`TORSO_HOST`]: handguide_protocol::can::TORSO_HOST

pub mod config;
pub mod node;

pub use config::ArmNodeConfig;
pub use handguide_cores::arm::{ArmCore, ArmCoreConfig, ArmHealth, ArmLoop, ArmTick};
pub use node::{ArmExit, run_arm_node};

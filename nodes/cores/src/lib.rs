//! # handguide-cores
//!
//! The pure node cores of handguide: each node's logic with no Zenoh, no tokio, no sockets
//! and no clock of its own. Typed messages (as bytes, through [`inbox::Inbox`]) and CAN
//! frames go in with the node's time; typed messages and CAN frames come out. The node
//! programs (`handguide node <name>`) are thin shells that wire a core to Zenoh and a CAN
//! backend; the simulator's in-process runner drives the very same cores at the same ticks
//! and in the same order as the Zenoh lockstep (`docs/ARCHITECTURE.md`).
//!
//! - [`arm`]: joint feedback → impedance + gravity compensation → torque frames, joint
//!   states ([`arm::ArmCore`]).
//! - [`guide`]: joint states → force estimates → the guide's velocity command
//!   ([`guide::GuideCore`]).
//! - [`base`]: command arbitration, limits, watchdog, e-stop, steering, odometry, wheel
//!   frames ([`base::BaseCore`]).
//! - [`teleop`]: gamepad input events → the paper's F710 mapping → the teleop command
//!   ([`teleop::TeleopCore`]).
//! - [`can`]: what a CAN backend delivers ([`can::CanEvent`]).
//! - [`estop`]: the one e-stop receive policy every actuating node applies.
//! - [`supervision`]: the host side of the CAN heartbeat supervision (silent, hung devices).
//! - [`inbox`]: typed messages as bytes: stamp and encode out, decode and check in, counted.
//! - [`params`]: run-time parameters (list, get, validated set).
//! - [`rigs`]: steady-state feeds of each core, for the benches and the allocation counts.

pub mod arm;
pub mod base;
pub mod can;
pub mod estop;
pub mod guide;
pub mod inbox;
pub mod params;
pub mod rigs;
pub mod supervision;
pub mod teleop;

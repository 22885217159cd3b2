//! # handguide
//!
//! The node programs of handguide, each a thin async shell over Zenoh and CAN around a pure
//! core (from `handguide-control` or a `*::core` module here), so the logic is tested with
//! recorded inputs and the shell with real Zenoh sessions on loopback.
//!
//! - [`zenoh_config`]: the one place Zenoh configs are built (deploy files + CLI flags).
//! - [`clock`]: the injected clock (wall or simulated).
//! - [`io`]: typed publish and the checked, counted receive path.
//! - [`can_backend`]: SocketCAN, the simulated bus over Zenoh, loopback.
//! - [`runtime`]: shutdown, node context, errors.
//! - [`base`]: the base node (arbitration, limits, watchdog, e-stop, steering, odometry).
//! - `viz` (feature `viz`, default): the rerun visualisation sink, `.rrd` recording of sim
//!   runs (`docs/VISUALISATION.md`).
//! - [`arm`]: the arm node (joint modules on CAN, impedance + gravity, joint states).
//! - [`guide`]: the guide node (joint states → force estimates → guide command).
//! - [`teleop`]: the teleop node (evdev gamepad → F710 mapping → teleop command).
//! - [`params`]: run-time parameters (the `<ns>/param/<node>` queryable).
//! - [`sim_node`]: the simulator as a node (CAN tunnel, clock, truth) and lockstep.
//! - [`embedded`]: `handguide sim`, every node and the simulator in one process (with
//!   `--save`, the monitor too, recording to an `.rrd`).
//! - `monitor` (feature `viz`): `handguide monitor`, a robot's Zenoh namespace → rerun.
//!
//! Node list, keys and the watchdog proof: `docs/NODES.md`.

pub mod arm;
pub mod base;
pub mod can_backend;
pub mod clock;
pub mod embedded;
pub mod gauges;
pub mod guide;
pub mod io;
#[cfg(feature = "viz")]
pub mod monitor;
pub mod params;
pub mod recording;
pub mod ros2;
pub mod runtime;
pub mod shell;
pub mod sim_node;
pub mod teleop;
#[cfg(feature = "viz")]
pub mod viz;
pub mod zenoh_config;

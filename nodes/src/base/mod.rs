//! The base node: command arbitration, limits, watchdog and e-stop around the AZIMUT-3
//! steering controller, with wheel modules on CAN.
//!
//! - [`core`]: the pure logic ([`BaseCore`]), and the safety bounds it guarantees.
//! - [`config`]: the node's config file.
//! - [`node`]: the thin async shell over Zenoh and a [`CanBackend`](crate::can_backend::CanBackend).

pub mod config;
pub mod core;
pub mod node;

pub use config::{BaseNodeConfig, ClockKind};
pub use core::{BaseConfigError, BaseCore, BaseCoreConfig, BaseOutput};
pub use node::{BaseExit, run_base_node};

//! The base node: command arbitration, limits, watchdog and e-stop around the AZIMUT-3
//! steering controller, with wheel modules on CAN.
//!
//! - [`core`]: the pure logic ([`BaseCore`]), and the safety bounds it guarantees.
//! - [`config`]: the node's config file.
//! - [`node`]: the thin async shell over Zenoh and a [`CanBackend`](crate::can_backend::CanBackend).

pub mod config;
pub mod node;

pub use config::BaseNodeConfig;
pub use handguide_cores::base::{
    BaseConfigError, BaseCore, BaseCoreConfig, BaseLoop, BaseOutput, BaseStepOut,
};
pub use node::{BaseExit, run_base_node};

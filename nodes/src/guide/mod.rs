//! The guide node: both arms' joint states → force estimates (paper section II) → the guide's
//! base velocity command.
//!
//! - [`core`]: the pure logic ([`GuideCore`]): staleness, estimation, guidance, parameters.
//! - [`config`]: the node's config file.
//! - [`node`]: the thin async shell over Zenoh.

pub mod config;
pub mod node;

pub use config::GuideNodeConfig;
pub use handguide_cores::guide::{GuideCore, GuideCoreConfig, GuideLoop, GuideOutput, GuideStep};
pub use node::{GuideExit, run_guide_node};

//! The teleop node: a Logitech F710 (or any evdev gamepad) → `<ns>/cmd_vel/teleop`, with the
//! paper's mapping, a dead zone, the robot's limits and a held enable button.
//!
//! - [`core`]: the pure logic ([`TeleopCore`]): events → gamepad state → command or nothing.
//! - [`evdev`]: finding and reading Linux input devices with `std` only, behind
//!   [`InputDevice`]/[`GamepadSource`] so tests feed recorded events.
//! - [`config`]: the node's config file.
//! - [`node`]: the thin async shell.
//!
//! [`InputDevice`]: evdev::InputDevice
//! [`GamepadSource`]: evdev::GamepadSource

pub mod config;
pub mod evdev;
pub mod node;

pub use config::TeleopNodeConfig;
pub use handguide_cores::teleop::{AxisMap, GamepadDecoder, TeleopCore, TeleopLoop};
pub use node::{TeleopExit, run_teleop_node};

//! The teleop node's configuration file (`deploy/nodes/teleop.toml`).

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::evdev::EvdevSource;
use crate::clock::ClockKind;
use crate::params::load_toml;
use crate::runtime::NodeError;
use handguide_cores::teleop::AxisMap;

/// Everything in a teleop node config file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TeleopNodeConfig {
    /// Zenoh key namespace (the robot's name).
    pub namespace: String,
    /// Node name.
    pub node: String,
    /// Robot description file (velocity limits); absent: the built-in IRL-1.
    pub robot: Option<PathBuf>,
    /// Zenoh JSON5 config file (the `--zenoh-config` flag overrides it).
    pub zenoh: Option<PathBuf>,
    /// Wall or simulated clock.
    pub clock: ClockKind,
    /// Command rate while the enable button is held, Hz (10..=200).
    pub rate_hz: f64,
    /// `auto`, an evdev device path (`/dev/input/by-id/...-event-joystick`), or `sim`: the
    /// simulator's gamepad on `<ns>/sim/gamepad` (with `clock = "sim"`).
    pub device: String,
    /// Device-name substrings `auto` accepts when udev has no joystick link.
    pub name_contains: Vec<String>,
    /// How often to look for a gamepad while none is attached, ms.
    pub rescan_ms: u64,
    /// Stop commanding after this long without any input event, ms (0: never; see
    /// docs/NODES.md on wireless pads that go out of range).
    pub idle_timeout_ms: u64,
    /// Which evdev codes are which control.
    pub axes: AxisMap,
    /// Diagnostics period, ms.
    pub diag_period_ms: u64,
}

impl Default for TeleopNodeConfig {
    fn default() -> Self {
        TeleopNodeConfig {
            namespace: "irl1".into(),
            node: "teleop".into(),
            robot: None,
            zenoh: None,
            clock: ClockKind::Wall,
            rate_hz: 50.0,
            device: "auto".into(),
            name_contains: vec!["F710".into(), "X-Box".into(), "Xbox".into()],
            rescan_ms: 1000,
            idle_timeout_ms: 0,
            axes: AxisMap::default(),
            diag_period_ms: 1000,
        }
    }
}

impl TeleopNodeConfig {
    /// Reads and validates a config file.
    pub fn load(path: &Path) -> Result<Self, NodeError> {
        let c: TeleopNodeConfig = load_toml(path)?;
        c.period_ns()?;
        Ok(c)
    }

    /// Command period, ns.
    pub fn period_ns(&self) -> Result<u64, NodeError> {
        if !(self.rate_hz.is_finite() && (10.0..=200.0).contains(&self.rate_hz)) {
            return Err(NodeError::Config(format!(
                "`rate_hz` = {} must be in 10..=200",
                self.rate_hz
            )));
        }
        if self.axes.axis_max <= self.axes.axis_min {
            return Err(NodeError::Config(
                "`axes`: axis_max must exceed axis_min".into(),
            ));
        }
        Ok((1e9 / self.rate_hz).round() as u64)
    }

    /// The evdev source this config names.
    pub fn evdev_source(&self) -> EvdevSource {
        EvdevSource {
            device: self.device.clone(),
            name_contains: self.name_contains.clone(),
        }
    }
}

//! The guide node's configuration file (`deploy/nodes/guide.toml`).

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::clock::ClockKind;
use crate::clock::lockstep::sim_window_too_narrow;
use crate::params::load_toml;
use crate::runtime::NodeError;
use handguide_cores::guide::{GuideCoreConfig, parse_mode};
use handguide_protocol::robot::DEFAULT_GAIN_SET;

const MS: u64 = 1_000_000;

/// Everything in a guide node config file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GuideNodeConfig {
    /// Zenoh key namespace (the robot's name).
    pub namespace: String,
    /// Node name.
    pub node: String,
    /// Robot description file; absent: the built-in IRL-1.
    pub robot: Option<PathBuf>,
    /// Zenoh JSON5 config file (the `--zenoh-config` flag overrides it).
    pub zenoh: Option<PathBuf>,
    /// Wall or simulated clock.
    pub clock: ClockKind,
    /// Step rate: `CmdVel` and `ArmWrench` are published at this rate, Hz (10..=500).
    pub rate_hz: f64,
    /// An arm whose last joint state is older than this contributes nothing, ms (≤ 100).
    pub stale_ms: u64,
    /// Joint states stamped further ahead than this are refused, ms.
    pub max_future_ms: u64,
    /// Initial estimator mode: `exact` (the default), `paper` (the paper's condition, with
    /// the gain set `paper`: run-time parameter `guidance.gain_set`) or `exact_axial`
    /// (run-time parameter `estimator.mode`).
    pub estimator_mode: String,
    /// Initial gain set of the robot description: `default` (its `[guidance]`) or one of
    /// its `[gain_sets.<name>]` (IRL-1: `paper`, Table II with the linear law); run-time
    /// parameter `guidance.gain_set`. A name the description lacks stops the node at
    /// start-up with the names it has.
    pub gain_set: String,
    /// Publish zero commands while an arm is fresh and nobody guides (true, the default:
    /// the guide holds the base against `nav` and `scripted`), or nothing (false: a
    /// navigator such as the ROS 2 bridge's `cmd_vel` may drive until a person pulls);
    /// run-time parameter `guidance.hold_when_idle`.
    pub hold_when_idle: bool,
    /// Diagnostics period, ms.
    pub diag_period_ms: u64,
}

impl Default for GuideNodeConfig {
    fn default() -> Self {
        GuideNodeConfig {
            namespace: "irl1".into(),
            node: "guide".into(),
            robot: None,
            zenoh: None,
            clock: ClockKind::Wall,
            rate_hz: 100.0,
            stale_ms: 50,
            max_future_ms: 20,
            estimator_mode: "exact".into(),
            gain_set: DEFAULT_GAIN_SET.into(),
            hold_when_idle: true,
            diag_period_ms: 1000,
        }
    }
}

impl GuideNodeConfig {
    /// Reads and validates a config file.
    pub fn load(path: &Path) -> Result<Self, NodeError> {
        let c: GuideNodeConfig = load_toml(path)?;
        c.core_config()?;
        Ok(c)
    }

    /// The core's configuration, validated.
    pub fn core_config(&self) -> Result<GuideCoreConfig, NodeError> {
        if !(self.rate_hz.is_finite() && (10.0..=500.0).contains(&self.rate_hz)) {
            return Err(NodeError::Config(format!(
                "`rate_hz` = {} must be in 10..=500",
                self.rate_hz
            )));
        }
        if !(1..=100).contains(&self.stale_ms) {
            return Err(NodeError::Config(format!(
                "`stale_ms` = {} must be in 1..=100",
                self.stale_ms
            )));
        }
        let mode = parse_mode(&self.estimator_mode)
            .map_err(|e| NodeError::Config(format!("`estimator_mode`: {e}")))?;
        let period_ns = (1e9 / self.rate_hz).round() as u64;
        if self.clock == ClockKind::Sim
            && let Some(reason) = sim_window_too_narrow(period_ns, self.max_future_ms)
        {
            return Err(NodeError::Config(format!("`max_future_ms`: {reason}")));
        }
        Ok(GuideCoreConfig {
            period_ns,
            stale_ns: self.stale_ms * MS,
            estimator_mode: mode,
            hold_when_idle: self.hold_when_idle,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The guide steps every 10 ms: on the simulator's clock its window must reach 20 ms
    /// (the deployed value); on the wall clock a narrower one stands.
    #[test]
    fn a_freshness_window_too_narrow_for_the_simulators_clock_is_refused() {
        let with = |clock, max_future_ms| GuideNodeConfig {
            clock,
            max_future_ms,
            ..GuideNodeConfig::default()
        };
        let e = with(ClockKind::Sim, 15)
            .core_config()
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("`max_future_ms`") && e.contains("narrower than 20 ms"),
            "{e}"
        );
        assert!(with(ClockKind::Sim, 20).core_config().is_ok());
        assert!(with(ClockKind::Wall, 15).core_config().is_ok());
    }
}

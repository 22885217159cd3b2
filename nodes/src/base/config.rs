//! The base node's configuration file (`deploy/nodes/base.toml`).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use handguide_protocol::can::schedule::{
    DEFAULT_EXCHANGE_RATE_HZ, Exchange, ScheduleConfig, check_load,
};
use handguide_protocol::msg::CmdSource;
use handguide_protocol::robot::RobotDescription;
use serde::Deserialize;

use crate::can_backend::CanBackendSpec;
use handguide_cores::base::{BaseConfigError, BaseCoreConfig};

const MS: u64 = 1_000_000;

use crate::clock::ClockKind;
use crate::clock::lockstep::sim_window_too_narrow;

/// Everything in a base node config file. Relative paths are relative to the working
/// directory (the repository root in every documented command).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaseNodeConfig {
    /// Zenoh key namespace (the robot's name).
    pub namespace: String,
    /// Node name (header source, `<ns>/diag/<node>`, `<ns>/alive/<node>`).
    pub node: String,
    /// Robot description file; absent: the built-in IRL-1.
    pub robot: Option<PathBuf>,
    /// CAN backend: `socketcan:<ifname>`, `sim:<bus>`, `ideal` or `loopback`.
    pub can: String,
    /// Zenoh JSON5 config file (the `--zenoh-config` flag overrides it).
    pub zenoh: Option<PathBuf>,
    /// Wall or simulated clock.
    pub clock: ClockKind,
    /// Control rate, Hz.
    pub rate_hz: f64,
    /// Watchdog, ms (≤ 200; with the period and the stop ramp ≤ 190).
    pub watchdog_ms: u64,
    /// Per-source timeouts, ms (each ≤ `watchdog_ms`; missing sources use `watchdog_ms`).
    pub source_timeout_ms: BTreeMap<String, u64>,
    /// Watchdog stop ramp, ms.
    pub stop_ramp_ms: u64,
    /// Commands stamped older than this are refused, ms.
    pub max_age_ms: u64,
    /// Commands stamped further ahead than this are refused, ms.
    pub max_future_ms: u64,
    /// Diagnostics period, ms.
    pub diag_period_ms: u64,
    /// A wheel module silent for longer than this latches a wheel fault, as does one never
    /// heard this long after the start, ms (default 300, the protocol's heartbeat timeout;
    /// two control periods to 2000).
    pub wheel_timeout_ms: u64,
    /// Odometry integrates only while every wheel's latest feedback is at most this old, ms
    /// (default 50; two control periods to `wheel_timeout_ms`).
    pub odometry_max_age_ms: u64,
}

impl Default for BaseNodeConfig {
    fn default() -> Self {
        BaseNodeConfig {
            namespace: "irl1".into(),
            node: "base".into(),
            robot: None,
            can: "loopback".into(),
            zenoh: None,
            clock: ClockKind::Wall,
            rate_hz: 100.0,
            watchdog_ms: 100,
            source_timeout_ms: BTreeMap::new(),
            stop_ramp_ms: 50,
            max_age_ms: 100,
            max_future_ms: 20,
            diag_period_ms: 1000,
            wheel_timeout_ms: 300,
            odometry_max_age_ms: 50,
        }
    }
}

/// A config file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum NodeConfigError {
    /// Unreadable.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// Not valid TOML for this config.
    #[error("{path}: {reason}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// A value is out of range.
    #[error(transparent)]
    Base(#[from] BaseConfigError),
    /// Another field is invalid.
    #[error("`{field}`: {reason}")]
    Field {
        /// The field.
        field: &'static str,
        /// Why.
        reason: String,
    },
}

impl BaseNodeConfig {
    /// Reads and validates a config file.
    pub fn load(path: &Path) -> Result<Self, NodeConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| NodeConfigError::Io {
            path: path.to_owned(),
            source,
        })?;
        let c: BaseNodeConfig = toml::from_str(&text).map_err(|e| NodeConfigError::Parse {
            path: path.to_owned(),
            reason: e.to_string(),
        })?;
        c.can_spec()?;
        c.robot()
            .and_then(|r| c.core_config(&r).map_err(Into::into))?;
        Ok(c)
    }

    /// The CAN backend asked for.
    pub fn can_spec(&self) -> Result<CanBackendSpec, NodeConfigError> {
        self.can
            .parse()
            .map_err(|e: crate::can_backend::BadCanSpec| NodeConfigError::Field {
                field: "can",
                reason: e.to_string(),
            })
    }

    /// The robot description (file or built-in).
    pub fn robot(&self) -> Result<RobotDescription, NodeConfigError> {
        match &self.robot {
            Some(p) => RobotDescription::load(p).map_err(|e| NodeConfigError::Parse {
                path: p.clone(),
                reason: e.to_string(),
            }),
            None => Ok(RobotDescription::irl1()),
        }
    }

    /// Control period, ns.
    pub fn period_ns(&self) -> Result<u64, BaseConfigError> {
        if !(self.rate_hz.is_finite() && (20.0..=1000.0).contains(&self.rate_hz)) {
            return Err(BaseConfigError::Invalid {
                field: "rate_hz",
                reason: format!("{} must be in 20..=1000", self.rate_hz),
            });
        }
        Ok((1e9 / self.rate_hz).round() as u64)
    }

    /// The worst-case load of the shared CAN bus with a command to each wheel module once
    /// per step (`rate_hz`), the modules' feedback and the arm joints' exchange at the
    /// schedule's planned rate ([`DEFAULT_EXCHANGE_RATE_HZ`]), for `robot`;
    /// refused over the 70 % ceiling, naming the rate that fits.
    pub fn bus_load(&self, robot: &RobotDescription) -> Result<f64, BaseConfigError> {
        let cfg = ScheduleConfig {
            wheel_command_rate_hz: self.rate_hz,
            ..ScheduleConfig::for_robot(robot, DEFAULT_EXCHANGE_RATE_HZ)
        };
        check_load(&cfg, Exchange::WheelCommands).map_err(|e| BaseConfigError::Invalid {
            field: "rate_hz",
            reason: e.to_string(),
        })
    }

    /// The core's configuration for `robot`, validated (the bus load included).
    pub fn core_config(&self, robot: &RobotDescription) -> Result<BaseCoreConfig, BaseConfigError> {
        let mut c = BaseCoreConfig::for_robot(robot)?;
        c.period_ns = self.period_ns()?;
        if self.clock == ClockKind::Sim
            && let Some(reason) = sim_window_too_narrow(c.period_ns, self.max_future_ms)
        {
            return Err(BaseConfigError::Invalid {
                field: "max_future_ms",
                reason,
            });
        }
        self.bus_load(robot)?;
        c.watchdog_ns = self.watchdog_ms.saturating_mul(MS);
        c.stop_ramp_ns = self.stop_ramp_ms.saturating_mul(MS);
        c.source_timeout_ns = [c.watchdog_ns; 4];
        c.wheel_timeout_ns = self.wheel_timeout_ms.saturating_mul(MS);
        c.odometry_max_age_ns = self.odometry_max_age_ms.saturating_mul(MS);
        for (name, ms) in &self.source_timeout_ms {
            let s: CmdSource =
                name.parse()
                    .map_err(|e: handguide_protocol::msg::UnknownSource| {
                        BaseConfigError::Invalid {
                            field: "source_timeout_ms",
                            reason: e.to_string(),
                        }
                    })?;
            let i = CmdSource::ALL.iter().position(|x| *x == s).unwrap_or(0);
            c.source_timeout_ns[i] = ms.saturating_mul(MS);
        }
        c.validate()?;
        Ok(c)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// On the simulator's clock a window narrower than the period (10 ms at 100 Hz) plus
    /// the realtime lead (10 ms) is refused, naming the field and the width it needs; on the
    /// wall clock, and at exactly 20 ms, it stands.
    #[test]
    fn a_freshness_window_too_narrow_for_the_simulators_clock_is_refused() {
        let robot = RobotDescription::irl1();
        let sim = |max_future_ms| BaseNodeConfig {
            clock: ClockKind::Sim,
            max_future_ms,
            ..BaseNodeConfig::default()
        };
        match sim(19).core_config(&robot) {
            Err(BaseConfigError::Invalid { field, reason }) => {
                assert_eq!(field, "max_future_ms");
                assert!(reason.contains("narrower than 20 ms"), "{reason}");
            }
            other => panic!("{other:?}"),
        }
        assert!(sim(20).core_config(&robot).is_ok());
        let wall = BaseNodeConfig {
            max_future_ms: 5,
            ..BaseNodeConfig::default()
        };
        assert!(wall.core_config(&robot).is_ok());
    }

    #[test]
    fn deploy_configs_load() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        // Relative paths in the files are relative to the repository root.
        std::env::set_current_dir(root).unwrap();
        for f in ["deploy/nodes/base.toml", "deploy/nodes/base-sim.toml"] {
            let c = BaseNodeConfig::load(&root.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
            assert_eq!(c.watchdog_ms, 100);
        }
    }

    #[test]
    fn bad_values_are_refused() {
        let robot = RobotDescription::irl1();
        let base = BaseNodeConfig::default();
        assert!(base.core_config(&robot).is_ok());
        for c in [
            BaseNodeConfig {
                watchdog_ms: 250,
                ..base.clone()
            },
            BaseNodeConfig {
                rate_hz: f64::NAN,
                ..base.clone()
            },
            BaseNodeConfig {
                rate_hz: 5.0,
                ..base.clone()
            },
            // In 20..=1000, but commands to 4 wheels at 600 Hz with the rest at 200 Hz
            // are 71.6 % of the bus.
            BaseNodeConfig {
                rate_hz: 600.0,
                ..base.clone()
            },
            BaseNodeConfig {
                source_timeout_ms: [("teleop".to_string(), 300)].into(),
                ..base.clone()
            },
            BaseNodeConfig {
                source_timeout_ms: [("estop".to_string(), 50)].into(),
                ..base.clone()
            },
            BaseNodeConfig {
                odometry_max_age_ms: 5,
                ..base.clone()
            },
            BaseNodeConfig {
                odometry_max_age_ms: 400,
                ..base.clone()
            },
        ] {
            assert!(c.core_config(&robot).is_err(), "{c:?}");
        }
        let c = BaseNodeConfig {
            source_timeout_ms: [("teleop".to_string(), 50)].into(),
            ..base.clone()
        };
        assert_eq!(c.core_config(&robot).unwrap().source_timeout_ns[0], 50 * MS);
        assert!(
            BaseNodeConfig {
                can: "can0".into(),
                ..base
            }
            .can_spec()
            .is_err()
        );
        assert!(toml::from_str::<BaseNodeConfig>("watchdg_ms = 3").is_err());
    }

    #[test]
    fn a_step_rate_the_bus_cannot_carry_is_refused_with_the_rate_that_fits() {
        let robot = RobotDescription::irl1();
        // The default 100 Hz: wheel commands under their planned share (50.6 %).
        let ok = BaseNodeConfig::default().bus_load(&robot).unwrap();
        assert!((ok - 0.5059).abs() < 1e-4, "{ok}");
        let c = BaseNodeConfig {
            rate_hz: 1000.0,
            ..BaseNodeConfig::default()
        };
        assert!(c.period_ns().is_ok(), "the loop itself allows it");
        let e = c.core_config(&robot).unwrap_err().to_string();
        for want in ["rate_hz", "1000 Hz", "70 %", "562.1 Hz"] {
            assert!(e.contains(want), "{e:?} lacks {want:?}");
        }
    }
}

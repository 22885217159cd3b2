//! The arm node's configuration file (`deploy/nodes/arm.toml`).

use std::path::{Path, PathBuf};

use handguide_protocol::can::schedule::{
    DEFAULT_EXCHANGE_RATE_HZ, Exchange, ScheduleConfig, check_load,
};
use handguide_protocol::msg::ArmSide;
use handguide_protocol::robot::RobotDescription;
use serde::Deserialize;

use crate::can_backend::CanBackendSpec;
use crate::clock::ClockKind;
use crate::clock::lockstep::sim_window_too_narrow;
use crate::params::load_toml;
use crate::runtime::NodeError;
use handguide_cores::arm::{ArmCoreConfig, ImpedanceLoop};

const MS: u64 = 1_000_000;

/// Everything in an arm node config file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmNodeConfig {
    /// Zenoh key namespace (the robot's name).
    pub namespace: String,
    /// Node name.
    pub node: String,
    /// Robot description file; absent: the built-in IRL-1.
    pub robot: Option<PathBuf>,
    /// CAN backend: `socketcan:<ifname>`, `sim:<bus>` or `loopback`.
    pub can: String,
    /// Zenoh JSON5 config file (the `--zenoh-config` flag overrides it).
    pub zenoh: Option<PathBuf>,
    /// Wall or simulated clock.
    pub clock: ClockKind,
    /// The arms this node drives (both by default: one process owns the torso's CAN host id).
    pub arms: Vec<ArmSide>,
    /// Control loop rate, Hz (a multiple of `exchange_rate_hz`, ≤ 2000).
    pub control_rate_hz: f64,
    /// CAN command exchange rate, Hz (the protocol schedule's 200 Hz: 54.8 % worst-case load).
    pub exchange_rate_hz: f64,
    /// A joint whose last feedback is older than this makes its arm stale, ms.
    pub feedback_timeout_ms: u64,
    /// E-stop resets stamped older than this are refused, ms.
    pub max_age_ms: u64,
    /// E-stop resets stamped further ahead than this are refused, ms.
    pub max_future_ms: u64,
    /// Diagnostics period, ms.
    pub diag_period_ms: u64,
    /// Where each joint's spring and damper are closed: `"modules"` (the default: the joint
    /// modules, at their own rate, given the gains in `JointGains` frames; the host sends the
    /// gravity compensation) or `"host"` (this node, at the exchange rate; the modules are
    /// torque actuators). docs/NODES.md, "Where the impedance loop is closed".
    pub impedance_loop: ImpedanceLoop,
}

impl Default for ArmNodeConfig {
    fn default() -> Self {
        ArmNodeConfig {
            namespace: "irl1".into(),
            node: "arm".into(),
            robot: None,
            can: "loopback".into(),
            zenoh: None,
            clock: ClockKind::Wall,
            arms: ArmSide::BOTH.to_vec(),
            control_rate_hz: 1000.0,
            exchange_rate_hz: DEFAULT_EXCHANGE_RATE_HZ,
            feedback_timeout_ms: 20,
            max_age_ms: 100,
            max_future_ms: 20,
            diag_period_ms: 1000,
            impedance_loop: ImpedanceLoop::default(),
        }
    }
}

impl ArmNodeConfig {
    /// Reads and validates a config file.
    pub fn load(path: &Path) -> Result<Self, NodeError> {
        let c: ArmNodeConfig = load_toml(path)?;
        c.can_spec()?;
        c.core_config()?;
        Ok(c)
    }

    /// The CAN backend asked for.
    pub fn can_spec(&self) -> Result<CanBackendSpec, NodeError> {
        match self.can.parse() {
            Ok(CanBackendSpec::Ideal) => Err(NodeError::Config(
                "`can`: `ideal` emulates wheel modules only (the base's); an arm needs \
                 `socketcan:<ifname>`, `sim:<bus>` or `loopback`"
                    .into(),
            )),
            Ok(spec) => Ok(spec),
            Err(e) => Err(NodeError::Config(format!("`can`: {e}"))),
        }
    }

    /// The worst-case load of the shared CAN bus with this node's joints exchanged at
    /// `exchange_rate_hz` (commands, and the joint modules' feedback at the same rate) and
    /// the wheels at the schedule's planned rate ([`DEFAULT_EXCHANGE_RATE_HZ`], the share
    /// reserved for the base host and the wheel modules), for `robot`;
    /// refused over the 70 % ceiling, naming the rate that fits (docs/PERFORMANCE.md, "CAN
    /// schedule").
    pub fn bus_load(&self, robot: &RobotDescription) -> Result<f64, NodeError> {
        let cfg = ScheduleConfig {
            wheel_command_rate_hz: DEFAULT_EXCHANGE_RATE_HZ,
            wheel_feedback_rate_hz: DEFAULT_EXCHANGE_RATE_HZ,
            ..ScheduleConfig::for_robot(robot, self.exchange_rate_hz)
        };
        check_load(&cfg, Exchange::Joints)
            .map_err(|e| NodeError::Config(format!("`exchange_rate_hz`: {e}")))
    }

    /// The core's configuration, validated.
    pub fn core_config(&self) -> Result<ArmCoreConfig, NodeError> {
        let bad = |m: String| Err(NodeError::Config(m));
        let (c, x) = (self.control_rate_hz, self.exchange_rate_hz);
        if !(c.is_finite() && (100.0..=2000.0).contains(&c)) {
            return bad(format!("`control_rate_hz` = {c} must be in 100..=2000"));
        }
        if !(x.is_finite() && (10.0..=c).contains(&x)) {
            return bad(format!(
                "`exchange_rate_hz` = {x} must be in 10..=control_rate_hz"
            ));
        }
        let ratio = c / x;
        if (ratio - ratio.round()).abs() > 1e-9 {
            return bad(format!(
                "`control_rate_hz` {c} must be a multiple of `exchange_rate_hz` {x}"
            ));
        }
        let period_ns = (1e9 / c).round() as u64;
        if self.clock == ClockKind::Sim
            && let Some(reason) = sim_window_too_narrow(period_ns, self.max_future_ms)
        {
            return bad(format!("`max_future_ms`: {reason}"));
        }
        let exchange_ns = period_ns * ratio.round() as u64;
        let timeout_ns = self.feedback_timeout_ms.saturating_mul(MS);
        if timeout_ns < 2 * exchange_ns || timeout_ns > 100 * MS {
            return bad(format!(
                "`feedback_timeout_ms` = {} must be in [2 exchange periods, 100]",
                self.feedback_timeout_ms
            ));
        }
        if self.arms.is_empty() {
            return bad("`arms` is empty".into());
        }
        let mut arms = self.arms.clone();
        arms.dedup();
        Ok(ArmCoreConfig {
            period_ns,
            exchange_every: ratio.round() as u32,
            feedback_timeout_ns: timeout_ns,
            arms,
            impedance_loop: self.impedance_loop,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_impedance_loop_is_the_modules_unless_the_file_says_host() {
        let parse = |text: &str| toml::from_str::<ArmNodeConfig>(text);
        assert_eq!(
            parse("").unwrap().core_config().unwrap().impedance_loop,
            ImpedanceLoop::Modules
        );
        let host = parse("impedance_loop = \"host\"").unwrap();
        assert_eq!(
            host.core_config().unwrap().impedance_loop,
            ImpedanceLoop::Host
        );
        let e = parse("impedance_loop = \"wrist\"").unwrap_err().to_string();
        assert!(
            e.contains("wrist") && e.contains("modules") && e.contains("host"),
            "{e}"
        );
        // The deployed files say so explicitly.
        for f in ["arm.toml", "arm-sim.toml"] {
            let path = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("deploy/nodes")
                .join(f);
            let c = ArmNodeConfig::load(&path).unwrap();
            assert_eq!(c.impedance_loop, ImpedanceLoop::Modules, "{f}");
        }
    }

    /// The arm steps every 1 ms: on the simulator's clock its window must reach 11 ms.
    #[test]
    fn a_freshness_window_too_narrow_for_the_simulators_clock_is_refused() {
        let sim = |max_future_ms| ArmNodeConfig {
            clock: ClockKind::Sim,
            max_future_ms,
            ..ArmNodeConfig::default()
        };
        let e = sim(10).core_config().unwrap_err().to_string();
        assert!(
            e.contains("`max_future_ms`") && e.contains("narrower than 11 ms"),
            "{e}"
        );
        assert!(sim(11).core_config().is_ok());
    }

    #[test]
    fn an_exchange_rate_the_bus_cannot_carry_is_refused_with_the_rate_that_fits() {
        let robot = RobotDescription::irl1();
        let ok = ArmNodeConfig::default().bus_load(&robot).unwrap();
        assert!((ok - 0.5479).abs() < 1e-4, "{ok}");
        // 250 Hz fits (the wheels at their planned 200 Hz: 62.6 %), 1 kHz does not.
        let c = ArmNodeConfig {
            exchange_rate_hz: 250.0,
            ..ArmNodeConfig::default()
        };
        assert!(c.core_config().is_ok() && c.bus_load(&robot).unwrap() < 0.70);
        let c = ArmNodeConfig {
            exchange_rate_hz: 1000.0,
            ..ArmNodeConfig::default()
        };
        assert!(c.core_config().is_ok(), "the loop itself allows it");
        let e = c.bus_load(&robot).unwrap_err().to_string();
        for want in ["exchange_rate_hz", "1000 Hz", "70 %", "290.5 Hz"] {
            assert!(e.contains(want), "{e:?} lacks {want:?}");
        }
    }

    #[test]
    fn the_ideal_wheel_bus_is_refused_for_an_arm_by_name() {
        let c = ArmNodeConfig {
            can: "ideal".into(),
            ..ArmNodeConfig::default()
        };
        let e = c.can_spec().unwrap_err().to_string();
        assert!(e.contains("`ideal` emulates wheel modules only"), "{e}");
        for ok in ["loopback", "sim:torso", "socketcan:can1"] {
            let c = ArmNodeConfig {
                can: ok.into(),
                ..ArmNodeConfig::default()
            };
            assert!(c.can_spec().is_ok(), "{ok}");
        }
    }
}

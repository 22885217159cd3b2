//! The IRL-1 CAN schedule: which frames go on the one 1 Mbps bus how often, and the
//! worst-case load they add up to (every frame at its worst-case stuffed length,
//! [`timing::worst_case_frame_bits`]).
//!
//! Per exchange period, each of the 8 arm joints gets a [`JointCommand`] (3 bytes, 85 bits
//! worst case) and answers with a [`JointFeedback`] (7 bytes, 125 bits); each of the 4 wheel
//! modules gets a [`WheelCommand`] (5 bytes, 105 bits) and answers with a
//! [`WheelFeedback`] (7 bytes, 125 bits): 2,600 bits per period. On top, at fixed rates,
//! [`JointGains`] at 10 Hz per joint and a [`Heartbeat`] at 10 Hz from each of the 20
//! modules and the 2 hosts: 27,900 bit/s.
//!
//! | exchange rate | frames/s | worst-case load |
//! |---|---|---|
//! | 100 Hz | 2,700 | 28.8 % |
//! | **200 Hz (default)** | **5,100** | **54.8 %** |
//! | 250 Hz | 6,300 | 67.8 % |
//! | 258 Hz (the 70 % ceiling) | 6,492 | 69.9 % |
//! | 1 kHz | 24,300 | 262.8 % |
//!
//! A 1 kHz exchange does not fit (the brief's own figure: 16,000 frames/s of arm traffic
//! alone against ~7,400 frames/s at 100 %). So the torso loop runs at 1 kHz on the latest
//! feedback (at most one 5 ms exchange period old) and the CAN exchange runs at
//! [`DEFAULT_EXCHANGE_RATE_HZ`] = 200 Hz, every fifth tick. 200 Hz rather than 250 Hz leaves
//! 15 % of the bus for the 8 IRL-1 modules outside this stack and for retransmissions after
//! errors; at 250 Hz the margin under 70 % would be 2 %. Where the arm needs stiffer or
//! better-damped behaviour than a 200 Hz outer loop gives, the joint modules close the
//! impedance loop locally with [`JointGains`], and the host only sends the feed-forward
//! (gravity) torque.
//!
//! Each host checks its own rate against the ceiling at start-up ([`check_load`], the other
//! host's streams at the plan's rate): the wheel commands follow the base's step rate (100 Hz
//! deployed), the wheel modules' feedback their own period (200 Hz), so the schedule carries
//! the three rates apart ([`ScheduleConfig::wheel_command_rate_hz`],
//! [`ScheduleConfig::wheel_feedback_rate_hz`]); [`max_rate_hz`] gives each host's ceiling.
//!
//! [`JointCommand`]: super::JointCommand
//! [`JointFeedback`]: super::JointFeedback
//! [`WheelCommand`]: super::WheelCommand
//! [`WheelFeedback`]: super::WheelFeedback
//! [`JointGains`]: super::JointGains
//! [`Heartbeat`]: super::Heartbeat

use super::heartbeat::{HEARTBEAT_RATE_HZ, Heartbeat};
use super::id::FunctionCode;
use super::joint::{JointCommand, JointFeedback, JointGains};
use super::layout::DeviceFrame;
use super::timing;
use super::wheel::{WheelCommand, WheelFeedback};
use crate::robot::RobotDescription;

/// The load the schedule must stay under (docs/DESIGN.md §6).
pub const MAX_LOAD_FRACTION: f64 = 0.70;
/// The chosen command/feedback exchange rate, Hz (see the module docs).
pub const DEFAULT_EXCHANGE_RATE_HZ: f64 = 200.0;
/// IRL-1's bus bit rate.
pub const IRL1_BITRATE_BPS: u32 = 1_000_000;
/// Controller modules on IRL-1's bus (all send heartbeats, including those outside this
/// stack).
pub const IRL1_MODULES: usize = 20;
/// Hosts on the bus (torso and base computers), each sending heartbeats.
pub const HOSTS: usize = 2;
/// Rate at which each joint's [`JointGains`] is refreshed, Hz.
pub const GAINS_RATE_HZ: f64 = 10.0;

/// What the schedule is made of.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScheduleConfig {
    /// Bus bit rate, bit/s.
    pub bitrate_bps: u32,
    /// Command + feedback exchange rate of every arm joint (the torso host's exchange; the
    /// joint modules feed back at the same rate), Hz.
    pub exchange_rate_hz: f64,
    /// Rate of each wheel module's command (the base host's: one per base step), Hz.
    pub wheel_command_rate_hz: f64,
    /// Rate of each wheel module's feedback (the module's own period), Hz.
    pub wheel_feedback_rate_hz: f64,
    /// Arm joint modules.
    pub arm_joints: usize,
    /// Wheel modules.
    pub wheels: usize,
    /// Gains refresh rate per joint, Hz.
    pub gains_rate_hz: f64,
    /// Heartbeat rate per sender, Hz.
    pub heartbeat_rate_hz: f64,
    /// Heartbeat senders (devices and hosts).
    pub heartbeat_senders: usize,
}

impl ScheduleConfig {
    /// IRL-1: 8 arm joints, 4 wheels, 20 modules and 2 hosts heartbeating, 1 Mbps, joints
    /// and wheels exchanged at `exchange_rate_hz`.
    pub fn irl1(exchange_rate_hz: f64) -> Self {
        ScheduleConfig {
            bitrate_bps: IRL1_BITRATE_BPS,
            exchange_rate_hz,
            wheel_command_rate_hz: exchange_rate_hz,
            wheel_feedback_rate_hz: exchange_rate_hz,
            arm_joints: 8,
            wheels: 4,
            gains_rate_hz: GAINS_RATE_HZ,
            heartbeat_rate_hz: HEARTBEAT_RATE_HZ,
            heartbeat_senders: IRL1_MODULES + HOSTS,
        }
    }

    /// The schedule of a described robot: its joints and wheels, at least
    /// [`IRL1_MODULES`] heartbeating modules, plus the hosts.
    pub fn for_robot(desc: &RobotDescription, exchange_rate_hz: f64) -> Self {
        let arm_joints = desc.arms.left.joints.len() + desc.arms.right.joints.len();
        let wheels = desc.base.wheels.len();
        ScheduleConfig {
            arm_joints,
            wheels,
            heartbeat_senders: (arm_joints + wheels).max(IRL1_MODULES) + HOSTS,
            ..Self::irl1(exchange_rate_hz)
        }
    }
}

/// One periodic stream of frames of one layout.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stream {
    /// What it is.
    pub function: FunctionCode,
    /// Data bytes per frame.
    pub data_len: usize,
    /// Frames per second, all nodes together.
    pub frames_per_s: f64,
    /// Worst-case bits per frame (stuffing and intermission included).
    pub worst_case_bits: u32,
}

impl Stream {
    fn new(function: FunctionCode, data_len: usize, frames_per_s: f64) -> Self {
        Stream {
            function,
            data_len,
            frames_per_s,
            worst_case_bits: timing::worst_case_frame_bits(data_len),
        }
    }

    /// Worst-case bits per second.
    pub fn bits_per_s(&self) -> f64 {
        self.frames_per_s * f64::from(self.worst_case_bits)
    }
}

/// The periodic traffic of a [`ScheduleConfig`].
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    /// Bus bit rate, bit/s.
    pub bitrate_bps: u32,
    /// The streams, in id-priority order.
    pub streams: Vec<Stream>,
}

impl Schedule {
    /// The streams `cfg` implies.
    pub fn new(cfg: &ScheduleConfig) -> Self {
        let joints = cfg.arm_joints as f64;
        let wheels = cfg.wheels as f64;
        let rate = cfg.exchange_rate_hz;
        let (wheel_cmd, wheel_fb) = (cfg.wheel_command_rate_hz, cfg.wheel_feedback_rate_hz);
        Schedule {
            bitrate_bps: cfg.bitrate_bps,
            streams: vec![
                Stream::new(
                    FunctionCode::WheelCommand,
                    WheelCommand::LEN,
                    wheels * wheel_cmd,
                ),
                Stream::new(FunctionCode::JointCommand, JointCommand::LEN, joints * rate),
                Stream::new(
                    FunctionCode::WheelFeedback,
                    WheelFeedback::LEN,
                    wheels * wheel_fb,
                ),
                Stream::new(
                    FunctionCode::JointFeedback,
                    JointFeedback::LEN,
                    joints * rate,
                ),
                Stream::new(
                    FunctionCode::JointGains,
                    JointGains::LEN,
                    joints * cfg.gains_rate_hz,
                ),
                Stream::new(
                    FunctionCode::Heartbeat,
                    Heartbeat::LEN,
                    cfg.heartbeat_senders as f64 * cfg.heartbeat_rate_hz,
                ),
            ],
        }
    }

    /// Frames per second, all streams.
    pub fn frames_per_s(&self) -> f64 {
        self.streams.iter().map(|s| s.frames_per_s).sum()
    }

    /// Worst-case bits per second, all streams.
    pub fn bits_per_s(&self) -> f64 {
        self.streams.iter().map(Stream::bits_per_s).sum()
    }

    /// Worst-case fraction of the bus time used (1.0 = saturated).
    pub fn load_fraction(&self) -> f64 {
        self.bits_per_s() / f64::from(self.bitrate_bps.max(1))
    }
}

/// IRL-1's worst-case bus load at `exchange_rate_hz`.
///
/// ```
/// use handguide_protocol::can::schedule::{DEFAULT_EXCHANGE_RATE_HZ, MAX_LOAD_FRACTION, load_fraction};
///
/// assert!(load_fraction(DEFAULT_EXCHANGE_RATE_HZ) <= MAX_LOAD_FRACTION); // 54.8 %
/// assert!(load_fraction(1000.0) > 1.0); // a 1 kHz exchange does not fit
/// ```
pub fn load_fraction(exchange_rate_hz: f64) -> f64 {
    Schedule::new(&ScheduleConfig::irl1(exchange_rate_hz)).load_fraction()
}

/// Which host's exchange a rate belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exchange {
    /// Joints and wheels together (the schedule's plan: one rate for both).
    Both,
    /// The arm joints' exchange (the torso host, `arm` node's `exchange_rate_hz`).
    Joints,
    /// The wheel modules' commands (the base host, one per `base` node step).
    WheelCommands,
}

impl std::fmt::Display for Exchange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Exchange::Both => "the joint and wheel exchange",
            Exchange::Joints => "the arm joints' exchange",
            Exchange::WheelCommands => "the wheel commands",
        })
    }
}

impl Exchange {
    fn with_rate(self, cfg: &ScheduleConfig, rate_hz: f64) -> ScheduleConfig {
        match self {
            Exchange::Both => ScheduleConfig {
                exchange_rate_hz: rate_hz,
                wheel_command_rate_hz: rate_hz,
                wheel_feedback_rate_hz: rate_hz,
                ..*cfg
            },
            Exchange::Joints => ScheduleConfig {
                exchange_rate_hz: rate_hz,
                ..*cfg
            },
            Exchange::WheelCommands => ScheduleConfig {
                wheel_command_rate_hz: rate_hz,
                ..*cfg
            },
        }
    }

    fn rate_hz(self, cfg: &ScheduleConfig) -> f64 {
        match self {
            Exchange::Both | Exchange::Joints => cfg.exchange_rate_hz,
            Exchange::WheelCommands => cfg.wheel_command_rate_hz,
        }
    }
}

/// The highest exchange rate at which `cfg` (its other rates unchanged) stays at or under
/// `max_load`; zero if the fixed-rate traffic alone exceeds it. Joints and wheels together.
pub fn max_exchange_rate_hz(cfg: &ScheduleConfig, max_load: f64) -> f64 {
    max_rate_hz(cfg, Exchange::Both, max_load)
}

/// The highest rate of `exchange` at which `cfg` (every other rate unchanged) stays at or
/// under `max_load`; zero if the rest of the traffic alone exceeds it.
pub fn max_rate_hz(cfg: &ScheduleConfig, exchange: Exchange, max_load: f64) -> f64 {
    let fixed = Schedule::new(&exchange.with_rate(cfg, 0.0)).bits_per_s();
    let per_hz = Schedule::new(&exchange.with_rate(cfg, 1.0)).bits_per_s() - fixed;
    let budget = max_load * f64::from(cfg.bitrate_bps) - fixed;
    if per_hz <= 0.0 || budget <= 0.0 {
        0.0
    } else {
        budget / per_hz
    }
}

/// A host's configured rate whose worst-case schedule does not fit under the ceiling.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "worst-case CAN bus load {load_pct:.1} % with {exchange} at {rate_hz} Hz exceeds \
     the {max_pct:.0} % ceiling (the other host's streams at {other_rate_hz} Hz); the \
     highest rate that fits is {max_rate_hz:.1} Hz"
)]
pub struct OverBudget {
    /// The exchange whose rate was checked.
    pub exchange: Exchange,
    /// Its configured rate, Hz.
    pub rate_hz: f64,
    /// The other host's rate the check assumed, Hz.
    pub other_rate_hz: f64,
    /// Worst-case load at the configured rate, percent.
    pub load_pct: f64,
    /// The ceiling, percent.
    pub max_pct: f64,
    /// The highest rate of `exchange` that fits, Hz.
    pub max_rate_hz: f64,
}

/// Checks that `cfg` stays at or under [`MAX_LOAD_FRACTION`] and returns its worst-case load
/// fraction; `exchange` names the rate a refusal is about (the host's own, checked with the
/// other host at the rate `cfg` gives it).
pub fn check_load(cfg: &ScheduleConfig, exchange: Exchange) -> Result<f64, OverBudget> {
    let load = Schedule::new(cfg).load_fraction();
    if load.is_finite() && load <= MAX_LOAD_FRACTION {
        return Ok(load);
    }
    let other_rate_hz = match exchange {
        Exchange::Both | Exchange::Joints => cfg.wheel_command_rate_hz,
        Exchange::WheelCommands => cfg.exchange_rate_hz,
    };
    Err(OverBudget {
        exchange,
        rate_hz: exchange.rate_hz(cfg),
        other_rate_hz,
        load_pct: load * 100.0,
        max_pct: MAX_LOAD_FRACTION * 100.0,
        max_rate_hz: max_rate_hz(cfg, exchange, MAX_LOAD_FRACTION),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_rate_stays_under_seventy_percent() {
        let load = load_fraction(DEFAULT_EXCHANGE_RATE_HZ);
        assert!(load <= MAX_LOAD_FRACTION, "{load}");
        // The figures in the module docs and docs/PROTOCOL.md.
        assert!((load - 0.5479).abs() < 1e-9, "{load}");
        let s = Schedule::new(&ScheduleConfig::irl1(DEFAULT_EXCHANGE_RATE_HZ));
        assert_eq!(s.frames_per_s(), 5100.0);
    }

    #[test]
    fn documented_table() {
        for (rate, frames, load) in [
            (100.0, 2700.0, 0.2879),
            (250.0, 6300.0, 0.6779),
            (258.0, 6492.0, 0.6987),
            (1000.0, 24300.0, 2.6279),
        ] {
            let s = Schedule::new(&ScheduleConfig::irl1(rate));
            assert_eq!(s.frames_per_s(), frames, "{rate}");
            assert!(
                (s.load_fraction() - load).abs() < 1e-9,
                "{rate}: {}",
                s.load_fraction()
            );
        }
    }

    #[test]
    fn per_period_and_fixed_bits() {
        // 8 × (85 + 125) + 4 × (105 + 125) = 2,600 bits per exchange period.
        let c = ScheduleConfig::irl1(1.0);
        let fixed = Schedule::new(&ScheduleConfig {
            exchange_rate_hz: 0.0,
            wheel_command_rate_hz: 0.0,
            wheel_feedback_rate_hz: 0.0,
            ..c
        })
        .bits_per_s();
        assert_eq!(Schedule::new(&c).bits_per_s() - fixed, 2600.0);
        // 8 × 10 × 115 + 22 × 10 × 85.
        assert_eq!(fixed, 27_900.0);
    }

    #[test]
    fn ceiling_rate() {
        let max = max_exchange_rate_hz(&ScheduleConfig::irl1(0.0), MAX_LOAD_FRACTION);
        assert!((max - 258.5).abs() < 0.1, "{max}");
        assert!(load_fraction(max) <= MAX_LOAD_FRACTION + 1e-12);
        // A 1 kHz exchange would be far over.
        assert!(load_fraction(1000.0) > 1.0);
    }

    #[test]
    fn irl1_description_matches_the_fixed_config() {
        let desc = RobotDescription::irl1();
        assert_eq!(
            ScheduleConfig::for_robot(&desc, DEFAULT_EXCHANGE_RATE_HZ),
            ScheduleConfig::irl1(DEFAULT_EXCHANGE_RATE_HZ)
        );
    }

    #[test]
    fn each_hosts_ceiling_counts_the_other_host_at_its_rate() {
        // Joints alone: 8 × 210 bits per exchange; wheels alone: 4 × 230.
        let plan = ScheduleConfig::irl1(DEFAULT_EXCHANGE_RATE_HZ);
        let joints = max_rate_hz(&plan, Exchange::Joints, MAX_LOAD_FRACTION);
        // (700,000 − 27,900 − 4 × 230 × 200) / (8 × 210)
        assert!((joints - (700_000.0 - 27_900.0 - 184_000.0) / 1680.0).abs() < 1e-9);
        // Wheel commands alone: 4 × 105 bits each, the feedback staying at 200 Hz.
        let wheels = max_rate_hz(&plan, Exchange::WheelCommands, MAX_LOAD_FRACTION);
        let fixed = 27_900.0 + 336_000.0 + 4.0 * 125.0 * 200.0;
        assert!((wheels - (700_000.0 - fixed) / 420.0).abs() < 1e-9);
        // Both at once is the documented 258.5 Hz, under either alone.
        let both = max_exchange_rate_hz(&plan, MAX_LOAD_FRACTION);
        assert!(both < joints && both < wheels);
        // At each ceiling the load is the ceiling.
        for (ex, rate) in [
            (Exchange::Joints, joints),
            (Exchange::WheelCommands, wheels),
        ] {
            let at = ex.with_rate(&plan, rate);
            assert!((Schedule::new(&at).load_fraction() - MAX_LOAD_FRACTION).abs() < 1e-12);
        }
    }

    #[test]
    fn an_over_budget_rate_is_refused_naming_the_rate_that_fits() {
        let plan = ScheduleConfig::irl1(DEFAULT_EXCHANGE_RATE_HZ);
        assert!((check_load(&plan, Exchange::Joints).unwrap() - 0.5479).abs() < 1e-9);
        let fast_arm = ScheduleConfig {
            exchange_rate_hz: 1000.0,
            ..plan
        };
        let e = check_load(&fast_arm, Exchange::Joints).unwrap_err();
        assert_eq!(e.rate_hz, 1000.0);
        assert_eq!(e.other_rate_hz, 200.0);
        assert!(e.load_pct > 100.0, "{e}");
        assert!((e.max_rate_hz - 290.5).abs() < 0.1, "{e}");
        let text = e.to_string();
        assert!(
            text.contains("1000 Hz") && text.contains("290.5 Hz"),
            "{text}"
        );
        let fast_base = ScheduleConfig {
            wheel_command_rate_hz: 1000.0,
            ..plan
        };
        let e = check_load(&fast_base, Exchange::WheelCommands).unwrap_err();
        assert_eq!((e.rate_hz, e.other_rate_hz), (1000.0, 200.0));
        assert!((e.max_rate_hz - 562.1).abs() < 0.1, "{e}");
        // Non-finite never passes.
        let nan = ScheduleConfig {
            exchange_rate_hz: f64::NAN,
            ..plan
        };
        assert!(check_load(&nan, Exchange::Joints).is_err());
    }
}

//! `<ns>/cmd_vel/<source>`: a base velocity command, and the sources the base node
//! arbitrates between.

use serde::{Deserialize, Serialize};

use super::{Message, bounds};
use crate::header::Header;
use crate::validate::{ValidationError, check};

/// Who commands the base. The base node follows the highest-priority source that has sent a
/// valid, fresh command within its watchdog window; the others are ignored, not summed.
///
/// Priority, highest first: [`Teleop`](CmdSource::Teleop) (a person holding the gamepad
/// overrides everything, as an operator expects), [`Guide`](CmdSource::Guide) (a person
/// pulling the arms), [`Nav`](CmdSource::Nav) (autonomy), [`Scripted`](CmdSource::Scripted)
/// (test scripts and simulator scenarios). The emergency stop is not a source: it is its own
/// message on `<ns>/estop`, latched, and above all of them.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum CmdSource {
    /// Gamepad teleoperation. Wire and key chunk: `"teleop"`.
    Teleop,
    /// Hand guiding from the arm forces. Wire and key chunk: `"guide"`.
    Guide,
    /// An autonomous navigator. Wire and key chunk: `"nav"`.
    Nav,
    /// Scripted commands (tests, simulator scenarios). Wire and key chunk: `"scripted"`.
    Scripted,
}

impl CmdSource {
    /// Every source, highest priority first.
    pub const ALL: [CmdSource; 4] = [
        CmdSource::Teleop,
        CmdSource::Guide,
        CmdSource::Nav,
        CmdSource::Scripted,
    ];

    /// Arbitration rank: higher wins.
    pub fn priority(self) -> u8 {
        match self {
            CmdSource::Teleop => 3,
            CmdSource::Guide => 2,
            CmdSource::Nav => 1,
            CmdSource::Scripted => 0,
        }
    }

    /// Name on the wire and in key expressions.
    pub fn as_str(self) -> &'static str {
        match self {
            CmdSource::Teleop => "teleop",
            CmdSource::Guide => "guide",
            CmdSource::Nav => "nav",
            CmdSource::Scripted => "scripted",
        }
    }
}

impl std::fmt::Display for CmdSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A name that is not a [`CmdSource`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown command source {0:?}")]
pub struct UnknownSource(pub String);

impl std::str::FromStr for CmdSource {
    type Err = UnknownSource;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        CmdSource::ALL
            .into_iter()
            .find(|c| c.as_str() == s)
            .ok_or_else(|| UnknownSource(s.to_owned()))
    }
}

/// A requested base velocity, in `{B}` (x forward, y left, yaw counter-clockwise).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct CmdVel {
    /// Envelope.
    pub header: Header,
    /// Who is commanding; must match the `<source>` chunk of the key it arrived on.
    pub source: CmdSource,
    /// Forward speed, m/s.
    pub x_mps: f64,
    /// Leftward speed, m/s.
    pub y_mps: f64,
    /// Yaw rate, rad/s.
    pub yaw_radps: f64,
}

impl Message for CmdVel {
    const KIND: &'static str = "cmd_vel";

    fn header(&self) -> &Header {
        &self.header
    }

    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        check("x_mps", self.x_mps, bounds::LINEAR_SPEED_MPS)?;
        check("y_mps", self.y_mps, bounds::LINEAR_SPEED_MPS)?;
        check("yaw_radps", self.yaw_radps, bounds::YAW_RATE_RADPS)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn priority_order_is_documented_order() {
        let p: Vec<u8> = CmdSource::ALL.iter().map(|s| s.priority()).collect();
        assert!(p.windows(2).all(|w| w[0] > w[1]));
        assert!(CmdSource::Teleop.priority() > CmdSource::Guide.priority());
    }

    #[test]
    fn names_round_trip() {
        for s in CmdSource::ALL {
            assert_eq!(s.as_str().parse::<CmdSource>(), Ok(s));
        }
        assert!("estop".parse::<CmdSource>().is_err());
    }
}

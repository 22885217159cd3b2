//! The node's clock, injected: wall time on the robot, the simulator's time in simulation.
//! Message stamps, freshness checks and the watchdog all read it, never `Instant::now()`.
//!
//! - [`ClockKind`]: which one a node config asks for.
//! - [`WallClock`], [`SimClockFollower`], [`ManualClock`]: the clocks.
//! - [`lockstep`]: the simulator-driven clock that takes part in lockstep, and the
//!   [`Ticker`](lockstep::Ticker) every node loop waits on (wall deadlines or lockstep).
//! - [`deadline`]: wall-clock steps at absolute deadlines from a thread of their own.

pub mod deadline;
pub mod lockstep;

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use handguide_protocol::msg::SimClock;
use serde::Deserialize;

/// Which clock the node reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClockKind {
    /// Wall time (the robot).
    #[default]
    Wall,
    /// The simulator's `<ns>/sim/clock`.
    Sim,
}

/// A source of time, ns.
pub trait Clock: Send + Sync + std::fmt::Debug {
    /// Now, ns. Never decreases.
    fn now_ns(&self) -> u64;

    /// The lockstep tick source of a simulator-driven clock (taken once, by the node's
    /// [`Ticker`](crate::clock::lockstep::Ticker)); `None` for every other clock.
    fn tick_source(&self) -> Option<lockstep::TickSource> {
        None
    }
}

/// Wall time that never jumps: the Unix time read once at start, plus the monotonic time
/// elapsed since. Stamps are comparable across machines whose clocks are synchronised
/// (chrony/PTP) at start, and a clock step during the run cannot make the node's own
/// messages or its watchdog jump.
#[derive(Debug, Clone)]
pub struct WallClock {
    start: Instant,
    start_unix_ns: u64,
}

impl WallClock {
    /// A clock anchored now.
    pub fn new() -> Self {
        let start_unix_ns = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
            .unwrap_or(0);
        WallClock {
            start: Instant::now(),
            start_unix_ns,
        }
    }
}

impl Default for WallClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for WallClock {
    fn now_ns(&self) -> u64 {
        let elapsed = u64::try_from(self.start.elapsed().as_nanos()).unwrap_or(u64::MAX);
        self.start_unix_ns.saturating_add(elapsed)
    }
}

/// Follows the simulator's `<ns>/sim/clock`: `now_ns` is the latest simulated time heard
/// (0 before the first). Time only moves forward: an older tick is ignored.
#[derive(Debug, Clone, Default)]
pub struct SimClockFollower {
    now: Arc<AtomicU64>,
}

impl SimClockFollower {
    /// A follower at time 0.
    pub fn new() -> Self {
        Self::default()
    }

    /// Takes a decoded clock message.
    pub fn observe(&self, msg: &SimClock) {
        self.advance_to(msg.sim_time_ns);
    }

    /// Moves time forward to `t_ns` (no-op if it is not later).
    pub fn advance_to(&self, t_ns: u64) {
        self.now.fetch_max(t_ns, Ordering::AcqRel);
    }
}

impl Clock for SimClockFollower {
    fn now_ns(&self) -> u64 {
        self.now.load(Ordering::Acquire)
    }
}

/// A clock a test moves by hand.
#[derive(Debug, Clone, Default)]
pub struct ManualClock(SimClockFollower);

impl ManualClock {
    /// A clock at `t_ns`.
    pub fn at(t_ns: u64) -> Self {
        let c = ManualClock::default();
        c.0.advance_to(t_ns);
        c
    }

    /// Moves forward by `dt_ns`.
    pub fn advance(&self, dt_ns: u64) {
        self.0.advance_to(self.now_ns().saturating_add(dt_ns));
    }
}

impl Clock for ManualClock {
    fn now_ns(&self) -> u64 {
        self.0.now_ns()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use handguide_protocol::{Header, NodeName};

    #[test]
    fn wall_clock_is_unix_time_and_monotonic() {
        let c = WallClock::new();
        let a = c.now_ns();
        let b = c.now_ns();
        assert!(b >= a);
        // After 2020-01-01.
        assert!(a > 1_577_836_800_000_000_000);
    }

    #[test]
    fn sim_clock_only_moves_forward() {
        let c = SimClockFollower::new();
        assert_eq!(c.now_ns(), 0);
        let msg = |t| SimClock {
            header: Header::new(NodeName::new("sim").unwrap(), 0, t),
            sim_time_ns: t,
        };
        c.observe(&msg(500));
        c.observe(&msg(300));
        assert_eq!(c.now_ns(), 500);
        let shared = c.clone();
        shared.observe(&msg(900));
        assert_eq!(c.now_ns(), 900);
        let m = ManualClock::at(10);
        m.advance(5);
        assert_eq!(m.now_ns(), 15);
    }
}

//! Simulated time.
//!
//! The simulator owns time: [`SimClock`] counts integer nanoseconds and is advanced by the
//! runner in fixed steps (1 ms at the default 1 kHz physics rate), never by the wall clock,
//! so a run is reproducible bit for bit and can go as fast as the host allows. Integer
//! nanoseconds keep every rate divider exact (no accumulated floating-point drift: step
//! 1 000 000 is at exactly 1000 s).
//!
//! Code that needs "now" takes a [`Clock`]: the runner's [`SimClock`] in simulation,
//! [`WallClock`] on the robot. When the nodes run against the simulator, they will be driven
//! by the simulated time the simulator publishes (over Zenoh, with the nodes); this module
//! only defines the clock and the trait they will read it through.

/// A source of the current time in nanoseconds since an arbitrary, fixed epoch.
pub trait Clock {
    /// Nanoseconds since the clock's epoch; never decreases.
    fn now_ns(&self) -> u64;

    /// [`Clock::now_ns`] in seconds.
    fn now_s(&self) -> f64 {
        self.now_ns() as f64 / 1e9
    }
}

/// The simulator's clock: integer nanoseconds from 0, advanced in fixed steps.
///
/// ```
/// use handguide_sim::clock::{Clock, SimClock};
///
/// let mut clock = SimClock::new(1_000_000).unwrap(); // 1 kHz
/// assert_eq!(clock.now_ns(), 0);
/// for _ in 0..1500 {
///     clock.advance();
/// }
/// assert_eq!(clock.now_ns(), 1_500_000_000);
/// assert_eq!(clock.steps(), 1500);
/// assert_eq!(clock.now_s(), 1.5);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SimClock {
    now_ns: u64,
    step_ns: u64,
    steps: u64,
}

/// A clock step that cannot be used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the clock step must be at least 1 ns")]
pub struct ZeroStep;

impl SimClock {
    /// A clock at 0 that advances by `step_ns` per [`SimClock::advance`].
    pub fn new(step_ns: u64) -> Result<Self, ZeroStep> {
        if step_ns == 0 {
            return Err(ZeroStep);
        }
        Ok(SimClock {
            now_ns: 0,
            step_ns,
            steps: 0,
        })
    }

    /// A clock stepping at `rate_hz` (the step is rounded to the nearest nanosecond; rates
    /// that divide 1 GHz are exact).
    pub fn with_rate_hz(rate_hz: u32) -> Result<Self, ZeroStep> {
        if rate_hz == 0 {
            return Err(ZeroStep);
        }
        let r = u64::from(rate_hz);
        Self::new((1_000_000_000 + r / 2) / r)
    }

    /// The fixed step.
    pub fn step_ns(&self) -> u64 {
        self.step_ns
    }

    /// The fixed step in seconds.
    pub fn step_s(&self) -> f64 {
        self.step_ns as f64 / 1e9
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Moves time forward by one step (saturating at `u64::MAX`, 584 years).
    pub fn advance(&mut self) {
        self.now_ns = self.now_ns.saturating_add(self.step_ns);
        self.steps += 1;
    }
}

impl Clock for SimClock {
    fn now_ns(&self) -> u64 {
        self.now_ns
    }
}

/// The host's monotonic clock, for code shared between the robot and the simulator.
#[derive(Debug, Clone, Copy)]
pub struct WallClock {
    epoch: std::time::Instant,
}

impl WallClock {
    /// A clock whose epoch is now.
    pub fn new() -> Self {
        WallClock {
            epoch: std::time::Instant::now(),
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
        u64::try_from(self.epoch.elapsed().as_nanos()).unwrap_or(u64::MAX)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_step_is_refused() {
        assert_eq!(SimClock::new(0), Err(ZeroStep));
        assert_eq!(SimClock::with_rate_hz(0), Err(ZeroStep));
    }

    #[test]
    fn rates_become_integer_steps() {
        assert_eq!(SimClock::with_rate_hz(1000).unwrap().step_ns(), 1_000_000);
        assert_eq!(SimClock::with_rate_hz(3).unwrap().step_ns(), 333_333_333);
    }

    #[test]
    fn a_million_steps_land_exactly() {
        let mut c = SimClock::with_rate_hz(1000).unwrap();
        for _ in 0..1_000_000 {
            c.advance();
        }
        assert_eq!(c.now_ns(), 1_000_000_000_000);
        assert_eq!(c.now_s(), 1000.0);
    }

    #[test]
    fn wall_clock_is_monotonic() {
        let c = WallClock::new();
        let a = c.now_ns();
        assert!(c.now_ns() >= a);
    }
}

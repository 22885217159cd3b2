//! Simulated time.
//!
//! The simulator owns time: [`StepClock`] counts integer nanoseconds and is advanced by the
//! runner in fixed steps (1 ms at the default 1 kHz physics rate), never by the wall clock,
//! so a run is reproducible bit for bit and can go as fast as the host allows. Integer
//! nanoseconds keep every rate divider exact (no accumulated floating-point drift: step
//! 1 000 000 is at exactly 1000 s).
//!
//! The nodes have clocks of their own (`handguide::clock`: wall time on the robot, the
//! simulator's time in simulation, taken from the `SimClock` messages this clock's time is
//! published in, or handed over by the in-process runner).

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
/// use handguide_sim::clock::{Clock, StepClock};
///
/// let mut clock = StepClock::new(1_000_000).unwrap(); // 1 kHz
/// assert_eq!(clock.now_ns(), 0);
/// for _ in 0..1500 {
///     clock.advance();
/// }
/// assert_eq!(clock.now_ns(), 1_500_000_000);
/// assert_eq!(clock.steps(), 1500);
/// assert_eq!(clock.now_s(), 1.5);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct StepClock {
    now_ns: u64,
    step_ns: u64,
    steps: u64,
}

/// A clock step that cannot be used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("the clock step must be at least 1 ns")]
pub struct ZeroStep;

impl StepClock {
    /// A clock at 0 that advances by `step_ns` per [`StepClock::advance`].
    pub fn new(step_ns: u64) -> Result<Self, ZeroStep> {
        if step_ns == 0 {
            return Err(ZeroStep);
        }
        Ok(StepClock {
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

impl Clock for StepClock {
    fn now_ns(&self) -> u64 {
        self.now_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_step_is_refused() {
        assert_eq!(StepClock::new(0), Err(ZeroStep));
        assert_eq!(StepClock::with_rate_hz(0), Err(ZeroStep));
    }

    #[test]
    fn rates_become_integer_steps() {
        assert_eq!(StepClock::with_rate_hz(1000).unwrap().step_ns(), 1_000_000);
        assert_eq!(StepClock::with_rate_hz(3).unwrap().step_ns(), 333_333_333);
    }

    #[test]
    fn a_million_steps_land_exactly() {
        let mut c = StepClock::with_rate_hz(1000).unwrap();
        for _ in 0..1_000_000 {
            c.advance();
        }
        assert_eq!(c.now_ns(), 1_000_000_000_000);
        assert_eq!(c.now_s(), 1000.0);
    }
}

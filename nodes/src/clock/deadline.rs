//! Wall-clock control steps at absolute deadlines, from a thread of their own.
//!
//! A node loop on a tokio `Interval` waits on tokio's timer wheel, which has a resolution of
//! 1 ms and rounds every deadline up to it: at 1 kHz a step lands anywhere in the next
//! millisecond, and one that misses its millisecond is a missed period (0.53 % of the arm's
//! steps in ten minutes on the 2-core machine, period jitter p99 ~1 ms: docs/PERFORMANCE.md,
//! "Sustained 1 kHz"). [`DeadlineTicker`] instead runs one OS thread per loop that sleeps
//! with `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` to `start + k·period` (absolute:
//! no drift from the time each wake-up takes), with its timer slack lowered to 1 ns, and
//! hands each deadline to the loop over a channel of one. The loop body stays where it was
//! (on the node's runtime, cancel-safe in `select!`); only the waiting moved.
//!
//! Missed deadlines are skipped, never burst: a loop still busy when its next deadline comes
//! finds one step waiting (the first it missed) and the thread sleeps to the first deadline
//! still ahead. The thread ends at the first deadline after the ticker is dropped.

use std::num::NonZeroU64;
use std::thread::JoinHandle;
use std::time::Duration;

use rustix::thread::{ClockId, clock_nanosleep_absolute, set_current_timer_slack};
use rustix::time::{Timespec, clock_gettime};
use tokio::sync::mpsc;
use tokio::sync::mpsc::error::TrySendError;

const NS_PER_S: u128 = 1_000_000_000;

/// Steps at `start + k·period` (k = 0, 1, …) on the monotonic clock, from a thread of their
/// own; see the module docs.
#[derive(Debug)]
pub struct DeadlineTicker {
    steps: mpsc::Receiver<u64>,
    /// Read by the tests only (that it ends); dropping it detaches the thread, which ends
    /// at its next deadline.
    #[cfg_attr(not(test), allow(dead_code))]
    thread: Option<JoinHandle<()>>,
}

impl DeadlineTicker {
    /// Starts the deadline thread (named `name`, e.g. `tick-arm`) for a loop of `period`;
    /// the first step is due at once. Fails only if the OS refuses a thread.
    pub fn start(name: &str, period: Duration) -> std::io::Result<DeadlineTicker> {
        let period_ns = period.as_nanos().max(1);
        let (tx, rx) = mpsc::channel(1);
        let thread = std::thread::Builder::new()
            .name(name.to_owned())
            .spawn(move || run(tx, period_ns))?;
        Ok(DeadlineTicker {
            steps: rx,
            thread: Some(thread),
        })
    }

    /// Waits for the next step; returns its index k (deadline `start + k·period`; indices
    /// jump over skipped deadlines). Cancel-safe. Pending forever if the thread has ended
    /// (it ends only when the ticker is dropped).
    pub async fn tick(&mut self) -> u64 {
        match self.steps.recv().await {
            Some(k) => k,
            None => std::future::pending().await,
        }
    }

    /// Stops the ticker and hands back its thread (which ends at its next deadline): for
    /// tests that check it does.
    #[cfg(test)]
    fn stop(mut self) -> JoinHandle<()> {
        self.steps.close();
        self.thread.take().expect("the thread is taken once")
    }
}

/// `t` on the monotonic clock, ns.
fn ns_of(t: Timespec) -> u128 {
    u128::try_from(t.tv_sec).unwrap_or(0) * NS_PER_S + u128::try_from(t.tv_nsec).unwrap_or(0)
}

fn timespec_of(ns: u128) -> Timespec {
    Timespec {
        tv_sec: i64::try_from(ns / NS_PER_S).unwrap_or(i64::MAX),
        tv_nsec: i64::try_from(ns % NS_PER_S).unwrap_or(0),
    }
}

/// The deadline thread: sleep to each deadline, hand it over, skip the ones already passed.
fn run(tx: mpsc::Sender<u64>, period_ns: u128) {
    // The default slack (50 µs for a normal thread) lets the kernel defer a wake-up to batch
    // timers; a control loop wants its deadline. Best effort: a refusal only costs precision.
    if let Err(e) = set_current_timer_slack(NonZeroU64::new(1)) {
        tracing::debug!(error = %e, "could not lower the tick thread's timer slack");
    }
    let start = ns_of(clock_gettime(ClockId::Monotonic));
    let mut k: u64 = 0;
    loop {
        let deadline = timespec_of(start + u128::from(k) * period_ns);
        // Interrupted by a signal: sleep again to the same absolute deadline.
        while let Err(rustix::io::Errno::INTR) =
            clock_nanosleep_absolute(ClockId::Monotonic, &deadline)
        {}
        match tx.try_send(k) {
            // Full: the loop has not taken the previous step yet; this one is skipped.
            Ok(()) | Err(TrySendError::Full(_)) => {}
            Err(TrySendError::Closed(_)) => return,
        }
        k = next_step(
            k,
            ns_of(clock_gettime(ClockId::Monotonic)) - start,
            period_ns,
        );
    }
}

/// The step after step `k`, `elapsed_ns` after the start: the next one, or the first whose
/// deadline is still ahead if that one has passed too (skipped, never burst).
fn next_step(k: u64, elapsed_ns: u128, period_ns: u128) -> u64 {
    let first_ahead = u64::try_from(elapsed_ns / period_ns + 1).unwrap_or(u64::MAX);
    k.saturating_add(1).max(first_ahead)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use std::time::Instant;

    use super::*;

    #[test]
    fn after_a_late_wake_up_the_next_step_is_the_first_deadline_still_ahead() {
        let ms = 1_000_000u128;
        // On time: the next one.
        assert_eq!(next_step(4, 4 * ms + 80_000, ms), 5);
        // Woke 3.5 periods late for step 4: 5, 6, 7 have passed, 8 is ahead.
        assert_eq!(next_step(4, 7 * ms + 500_000, ms), 8);
        // Exactly at a later deadline: that deadline has come, the next one is ahead.
        assert_eq!(next_step(4, 6 * ms, ms), 7);
        assert_eq!(next_step(u64::MAX, 0, ms), u64::MAX);
    }

    /// Steps come in order from 0; a loop that stalls for many periods finds the first step
    /// it missed waiting (one, the channel holds one), then steps go on in order.
    #[tokio::test]
    async fn steps_come_in_order_and_a_stalled_loop_finds_the_first_missed_one_waiting() {
        let mut t = DeadlineTicker::start("tick-test", Duration::from_millis(2)).unwrap();
        let mut last = t.tick().await;
        assert_eq!(last, 0, "the first step is due at once");
        for _ in 0..20 {
            let k = t.tick().await;
            assert!(k > last, "{k} after {last}");
            last = k;
        }
        std::thread::sleep(Duration::from_millis(30));
        let waiting = t.tick().await;
        assert_eq!(waiting, last + 1, "the first missed step waits");
        let next = t.tick().await;
        assert!(next > waiting, "{next} after {waiting}");
    }

    #[tokio::test]
    async fn a_dropped_ticker_ends_its_thread() {
        let mut t = DeadlineTicker::start("tick-test", Duration::from_millis(1)).unwrap();
        t.tick().await;
        let thread = t.stop();
        let until = Instant::now() + Duration::from_secs(5);
        while !thread.is_finished() && Instant::now() < until {
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        assert!(thread.is_finished(), "the tick thread outlived its ticker");
        thread.join().unwrap();
    }
}

//! Windowed diagnostics gauges, pure (the node passes its clock's time in):
//!
//! - [`LatencyWindow`]: the age of each accepted message at arrival (receiver clock − the
//!   sender's stamp), reported as `latency_p50_s` / `latency_p99_s` per diagnostics window;
//! - [`BusLoadMeter`]: the bits of every CAN frame a host sends and receives (on IRL-1's one
//!   bus each host hears every frame, so its own plus the received frames are the whole
//!   bus), as `can.bus_load`, the fraction of the window's bit time.
//!
//! - [`LoopMeter`]: a control loop's missed periods, achieved rate and diagnostics window.
//!
//! All reset when read, so each diagnostics message describes its own window.

use std::time::{Duration, Instant};

use handguide_protocol::can::CanFrame;
use handguide_protocol::can::timing::frame_bits;

/// Samples kept per window; beyond it the window keeps its first samples and counts the
/// rest in [`LatencyWindow::overflow`] (a 100 Hz input with a 1 s window uses 100).
pub const MAX_LATENCY_SAMPLES: usize = 8192;

/// Arrival ages of one window.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LatencyWindow {
    ages_ns: Vec<u64>,
    overflow: u64,
}

impl LatencyWindow {
    /// A message stamped `stamp_ns` accepted at `now_ns` (both on the node's clock; a stamp
    /// ahead of the receiver, within the freshness window, counts as age 0).
    pub fn record(&mut self, stamp_ns: u64, now_ns: u64) {
        if self.ages_ns.len() < MAX_LATENCY_SAMPLES {
            self.ages_ns.push(now_ns.saturating_sub(stamp_ns));
        } else {
            self.overflow += 1;
        }
    }

    /// Samples beyond [`MAX_LATENCY_SAMPLES`] in this window.
    pub fn overflow(&self) -> u64 {
        self.overflow
    }

    /// The window's median and 99th-percentile age in seconds (nearest rank), `None`
    /// without samples; starts a new window.
    pub fn take_percentiles_s(&mut self) -> Option<(f64, f64)> {
        let mut ages = std::mem::take(&mut self.ages_ns);
        self.overflow = 0;
        if ages.is_empty() {
            return None;
        }
        ages.sort_unstable();
        let rank = |p: f64| {
            let k = (p * ages.len() as f64).ceil() as usize;
            ages[k.clamp(1, ages.len()) - 1] as f64 * 1e-9
        };
        Some((rank(0.50), rank(0.99)))
    }
}

/// CAN bus load seen by one host.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BusLoadMeter {
    bitrate_bps: u32,
    bits: u64,
    since_ns: Option<u64>,
}

impl BusLoadMeter {
    /// A meter for a bus at `bitrate_bps` (IRL-1: 1 Mbit/s,
    /// `handguide_protocol::can::schedule::IRL1_BITRATE_BPS`).
    pub fn new(bitrate_bps: u32) -> Self {
        BusLoadMeter {
            bitrate_bps: bitrate_bps.max(1),
            bits: 0,
            since_ns: None,
        }
    }

    /// Frames put on the bus or heard on it.
    pub fn add<'a>(&mut self, frames: impl IntoIterator<Item = &'a CanFrame>) {
        for f in frames {
            self.bits += u64::from(frame_bits(f));
        }
    }

    /// The load since the last call (the first call starts the window and returns `None`),
    /// as a fraction of the bit time; starts a new window.
    pub fn take_load(&mut self, now_ns: u64) -> Option<f64> {
        let since = self.since_ns.replace(now_ns);
        let bits = std::mem::take(&mut self.bits);
        let window_ns = now_ns.saturating_sub(since?);
        if window_ns == 0 {
            return None;
        }
        let capacity_bits = f64::from(self.bitrate_bps) * window_ns as f64 * 1e-9;
        Some(bits as f64 / capacity_bits)
    }
}

/// A node loop's timing: missed periods per tick, the achieved rate per diagnostics
/// window, and when the next diagnostics message is due (wall time, passed in).
#[derive(Debug, Clone)]
pub struct LoopMeter {
    period: Duration,
    diag_period: Duration,
    last_tick: Option<Instant>,
    window_start: Instant,
    window_ticks: u64,
    next_diag: Instant,
    rate_hz: f64,
    /// |interval − period| of each tick of the open window, ns (as "ages" from 0).
    jitter: LatencyWindow,
    window_max_missed: u64,
    /// The last closed window's jitter p99, s, and longest missed run.
    jitter_p99_s: Option<f64>,
    max_missed_run: u64,
}

impl LoopMeter {
    /// A meter for a loop of `period`, publishing diagnostics every `diag_period` from
    /// `start`.
    pub fn new(period: Duration, diag_period: Duration, start: Instant) -> Self {
        LoopMeter {
            period: period.max(Duration::from_nanos(1)),
            diag_period,
            last_tick: None,
            window_start: start,
            window_ticks: 0,
            next_diag: start + diag_period,
            rate_hz: 0.0,
            jitter: LatencyWindow::default(),
            window_max_missed: 0,
            jitter_p99_s: None,
            max_missed_run: 0,
        }
    }

    /// The loop's period.
    pub fn period(&self) -> Duration {
        self.period
    }

    /// A tick at `now`: the periods missed since the previous tick (a gap of at least 1.5
    /// periods counts, rounded), 0 otherwise.
    pub fn tick(&mut self, now: Instant) -> u64 {
        self.window_ticks += 1;
        let Some(prev) = self.last_tick.replace(now) else {
            return 0;
        };
        let interval = now.saturating_duration_since(prev);
        let deviation = interval.abs_diff(self.period);
        self.jitter
            .record(0, u64::try_from(deviation.as_nanos()).unwrap_or(u64::MAX));
        let periods = interval.as_secs_f64() / self.period.as_secs_f64() - 1.0;
        let missed = if periods >= 0.5 {
            periods.round() as u64
        } else {
            0
        };
        self.window_max_missed = self.window_max_missed.max(missed);
        missed
    }

    /// Whether a diagnostics message is due at `now`; if so the window closes (its rate
    /// becomes [`LoopMeter::rate_hz`]) and the next one starts.
    pub fn diag_due(&mut self, now: Instant) -> bool {
        if now < self.next_diag {
            return false;
        }
        let secs = now
            .saturating_duration_since(self.window_start)
            .as_secs_f64();
        self.rate_hz = self.window_ticks as f64 / secs.max(1e-9);
        self.window_ticks = 0;
        self.jitter_p99_s = self.jitter.take_percentiles_s().map(|(_, p99)| p99);
        self.max_missed_run = std::mem::take(&mut self.window_max_missed);
        self.window_start = now;
        self.next_diag = now + self.diag_period;
        true
    }

    /// The achieved rate over the last closed window, Hz (0 before the first).
    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }

    /// The last closed window's period jitter and longest missed run, as gauges
    /// (`loop.jitter_p99_s` when the window had two ticks or more, `loop.max_missed_run`).
    pub fn loop_gauges(&self) -> Vec<(&'static str, f64)> {
        use handguide_protocol::msg::diag::names;
        let mut g = Vec::with_capacity(2);
        if let Some(p99) = self.jitter_p99_s {
            g.push((names::LOOP_JITTER_P99_S, p99));
        }
        g.push((names::LOOP_MAX_MISSED_RUN, self.max_missed_run as f64));
        g
    }
}

/// The gauges of one diagnostics window, starting new windows: the node's loop rate, the
/// arrival-age percentiles when messages were accepted, the bus load when metered.
pub fn window_gauges(
    loop_rate_hz: f64,
    latency: Option<&mut LatencyWindow>,
    bus: Option<&mut BusLoadMeter>,
    now_ns: u64,
) -> Vec<(&'static str, f64)> {
    use handguide_protocol::msg::diag::names;
    let mut g = vec![(names::LOOP_RATE_HZ, loop_rate_hz)];
    if let Some((p50, p99)) = latency.and_then(LatencyWindow::take_percentiles_s) {
        g.push((names::LATENCY_P50_S, p50));
        g.push((names::LATENCY_P99_S, p99));
    }
    if let Some(load) = bus.and_then(|b| b.take_load(now_ns)) {
        g.push((names::CAN_BUS_LOAD, load));
    }
    g
}

#[cfg(test)]
mod tests {
    use super::*;
    use handguide_protocol::can::schedule::{IRL1_BITRATE_BPS, ScheduleConfig};

    #[test]
    fn loop_meter_counts_missed_periods_and_the_rate() {
        let t0 = Instant::now();
        let ms = Duration::from_millis;
        let mut m = LoopMeter::new(ms(10), ms(1000), t0);
        let mut missed = 0;
        // 100 ticks 10 ms apart, one of them 35 ms after the previous (2.5 → 3 missed).
        let mut t = t0;
        for k in 0..100 {
            t += if k == 50 { ms(35) } else { ms(10) };
            missed += m.tick(t);
            if k == 10 {
                assert!(!m.diag_due(t), "not due before the diagnostics period");
            }
        }
        assert_eq!(missed, 3);
        assert!(m.diag_due(t));
        // 100 ticks over 1.025 s.
        assert!(
            (m.rate_hz() - 100.0 / 1.025).abs() < 1e-9,
            "{}",
            m.rate_hz()
        );
        assert!(!m.diag_due(t + ms(999)));
        assert!(m.diag_due(t + ms(1000)));
    }

    #[test]
    fn loop_meter_reports_the_windows_jitter_and_longest_missed_run() {
        use handguide_protocol::msg::diag::names;
        let t0 = Instant::now();
        let us = Duration::from_micros;
        let mut m = LoopMeter::new(us(1000), Duration::from_secs(1), t0);
        let gauge = |m: &LoopMeter, n: &str| m.loop_gauges().iter().find(|g| g.0 == n).map(|g| g.1);
        // 1 kHz for 1 s: every interval 1000 ± 20 µs, alternating, except 5 that are 1100 µs
        // (1 % of the intervals, under the p99 rank) and one 4.2 ms gap (3 missed, 3.2 ms
        // of jitter: the largest, above p99).
        let mut t = t0;
        for k in 0..1000 {
            t += match k {
                500 => us(4200),
                100..=104 => us(1100),
                _ if k % 2 == 0 => us(1020),
                _ => us(980),
            };
            m.tick(t);
        }
        assert!(m.diag_due(t + us(1)));
        // 999 intervals: 993 at 20 µs, 5 at 100 µs, one at 3200 µs; rank 99 % → 20 µs.
        let p99 = gauge(&m, names::LOOP_JITTER_P99_S).unwrap();
        assert!((p99 - 20e-6).abs() < 1e-9, "{p99}");
        assert_eq!(gauge(&m, names::LOOP_MAX_MISSED_RUN), Some(3.0));
        // The next window: steady, nothing missed; its gauges are its own.
        for _ in 0..1000 {
            t += us(1000);
            m.tick(t);
        }
        assert!(m.diag_due(t + us(1)));
        assert_eq!(gauge(&m, names::LOOP_JITTER_P99_S), Some(0.0));
        assert_eq!(gauge(&m, names::LOOP_MAX_MISSED_RUN), Some(0.0));
    }

    #[test]
    fn percentiles_of_a_known_distribution() {
        let mut w = LatencyWindow::default();
        assert_eq!(w.take_percentiles_s(), None);
        // Ages 1..=200 ms in shuffled order (stamp = now − age).
        for i in 0..200u64 {
            let age_ms = (i * 37) % 200 + 1;
            w.record(1_000_000_000 - age_ms * 1_000_000, 1_000_000_000);
        }
        let (p50, p99) = w.take_percentiles_s().unwrap();
        assert!((p50 - 0.100).abs() < 1e-12, "{p50}");
        assert!((p99 - 0.198).abs() < 1e-12, "{p99}");
        // A new window; a stamp from the future is age 0.
        w.record(2_000, 1_000);
        assert_eq!(w.take_percentiles_s(), Some((0.0, 0.0)));
    }

    #[test]
    fn a_full_window_counts_its_overflow() {
        let mut w = LatencyWindow::default();
        for _ in 0..MAX_LATENCY_SAMPLES + 5 {
            w.record(0, 10);
        }
        assert_eq!(w.overflow(), 5);
        assert!(w.take_percentiles_s().is_some());
        assert_eq!(w.overflow(), 0);
    }

    /// The meter over one second of IRL-1's 200 Hz exchange, every stream of the
    /// protocol's schedule sent at its rate with 0x55-patterned payloads (no stuff bits),
    /// reads the load the schedule computes analytically from worst-case (fully stuffed)
    /// frame lengths: never above it, and no further below than stuffing accounts for.
    #[test]
    fn one_second_of_the_exchange_reads_the_schedule_load() {
        use handguide_protocol::can::{CanId, schedule::Schedule};
        let schedule = Schedule::new(&ScheduleConfig::irl1(200.0));
        let analytic = schedule.load_fraction();
        let mut m = BusLoadMeter::new(IRL1_BITRATE_BPS);
        assert_eq!(m.take_load(0), None);
        for (k, s) in schedule.streams.iter().enumerate() {
            let frame = CanFrame::new(
                CanId::new(0x100 + k as u16).unwrap(),
                &[0x55; 8][..s.data_len],
            )
            .unwrap();
            let n = s.frames_per_s.round() as usize;
            m.add(std::iter::repeat_n(&frame, n));
        }
        let load = m.take_load(1_000_000_000).unwrap();
        assert!(
            load > 0.0 && load <= analytic + 1e-9,
            "{load} vs {analytic}"
        );
        // Stuffing adds at most ~20 % to a frame's length.
        assert!(load > 0.75 * analytic, "{load} vs {analytic}");
        // The next window is empty.
        assert_eq!(m.take_load(2_000_000_000), Some(0.0));
    }
}

//! How smooth the robot's motion is: the metrics of [`RunSummary`](crate::summary::RunSummary)
//! that show a limit cycle between the person and the robot (speed and yaw rate sawing at
//! about 1 Hz, the corners of each saw tooth reversing the acceleration).
//!
//! The signal is the base's **executed** twist in `{B}` (the base plant's, the motion the
//! person feels through the grippers), sampled every [`SAMPLE_PERIOD_S`] (the guide's and
//! the base's period) from the physics steps. [`jerk_rms`] is the RMS over the samples of
//! the second difference divided by the period squared: of the planar velocity `(ẋ, ẏ)`
//! (m/s³) and of the yaw rate (rad/s³). A ramp (a steady acceleration) has none; every
//! reversal of the acceleration adds to it, so a motion that saws all along the path reads
//! several times higher than one that accelerates and brakes once per manoeuvre.
//!
//! Why not a band of the spectrum: the doorway's own manoeuvres (the turns into and out of
//! the loop, one to two seconds each) put as much of the yaw rate and speed into 0.5–3 Hz
//! as the sawing does, so a band-power measure could not tell the paper's sawing run from a
//! smooth one (measured: docs/SCENARIOS.md, "Smoothness").

/// Sampling period of the smoothness signals, s (100 Hz).
pub const SAMPLE_PERIOD_S: f64 = 0.01;

/// The executed twist, sampled every [`SAMPLE_PERIOD_S`].
#[derive(Debug, Clone, Default)]
pub(crate) struct TwistSamples {
    /// Physics steps between two samples.
    every: u64,
    x_mps: Vec<f64>,
    y_mps: Vec<f64>,
    yaw_radps: Vec<f64>,
}

impl TwistSamples {
    /// Samples every `every` physics steps (at least 1).
    pub(crate) fn new(every: u64) -> Self {
        TwistSamples {
            every: every.max(1),
            ..TwistSamples::default()
        }
    }

    /// The twist after physics step `step` (the count of steps taken); a non-finite
    /// component is taken as 0.
    pub(crate) fn observe(&mut self, step: u64, x_mps: f64, y_mps: f64, yaw_radps: f64) {
        if step.is_multiple_of(self.every) {
            let finite = |v: f64| if v.is_finite() { v } else { 0.0 };
            self.x_mps.push(finite(x_mps));
            self.y_mps.push(finite(y_mps));
            self.yaw_radps.push(finite(yaw_radps));
        }
    }

    /// The sampling period, s, for a physics step of `dt_s`.
    pub(crate) fn period_s(&self, dt_s: f64) -> f64 {
        self.every as f64 * dt_s
    }

    /// `(jerk_rms_mps3, yaw_jerk_rms_radps3)`.
    pub(crate) fn metrics(&self, dt_s: f64) -> (f64, f64) {
        let p = self.period_s(dt_s);
        let zero = vec![0.0; self.yaw_radps.len()];
        (
            jerk_rms(&self.x_mps, &self.y_mps, p),
            jerk_rms(&self.yaw_radps, &zero, p),
        )
    }
}

/// RMS magnitude of the jerk of the planar signal `(x, y)` sampled every `period_s`: the
/// second differences over `period_s²`, averaged over the `n − 2` interior samples. 0 for
/// fewer than 3 samples or a period that is not finite and positive.
pub fn jerk_rms(x: &[f64], y: &[f64], period_s: f64) -> f64 {
    let n = x.len().min(y.len());
    if n < 3 || !(period_s.is_finite() && period_s > 0.0) {
        return 0.0;
    }
    let p2 = period_s * period_s;
    let sum: f64 = (1..n - 1)
        .map(|i| {
            let jx = (x[i + 1] - 2.0 * x[i] + x[i - 1]) / p2;
            let jy = (y[i + 1] - 2.0 * y[i] + y[i - 1]) / p2;
            jx * jx + jy * jy
        })
        .sum();
    (sum / (n - 2) as f64).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{SQRT_2, TAU};

    fn sine(n: usize, period_s: f64, amp: f64, f_hz: f64) -> Vec<f64> {
        (0..n)
            .map(|i| amp * (TAU * f_hz * i as f64 * period_s).sin())
            .collect()
    }

    #[test]
    fn the_jerk_of_a_sinusoidal_velocity_is_its_amplitude_times_omega_squared() {
        // v = A sin(ω t): jerk −A ω² sin(ω t), RMS A ω² / √2 (the second difference is
        // within (ω p)² / 12 of the second derivative).
        let (n, p, a, f) = (4000, 0.01, 0.04, 1.0);
        let x = sine(n, p, a, f);
        let zero = vec![0.0; n];
        let w = TAU * f;
        let want = a * w * w / SQRT_2;
        let got = jerk_rms(&x, &zero, p);
        assert!(
            (got - want).abs() < want * (w * p).powi(2),
            "{got} vs {want}"
        );
        // The same in y adds in quadrature.
        let both = jerk_rms(&x, &x, p);
        assert!((both - want * SQRT_2).abs() < want * 2.0 * (w * p).powi(2));
    }

    #[test]
    fn a_saw_is_rougher_than_a_sinusoid_of_the_same_swing() {
        // The sawing seen in the doorway: ±0.045 m/s at about 1.25 Hz. A triangle wave
        // reverses its acceleration a = 4 A f within one sample at each of its 2 f corners a
        // second: a jerk of 2 a / p there, RMS 2 a / p · sqrt(2 f p) over the samples.
        let (n, p, amp, f) = (4000, 0.01, 0.045, 1.25);
        let tri: Vec<f64> = (0..n)
            .map(|i| {
                let ph = (i as f64 * p * f).fract();
                amp * (4.0 * (ph - 0.5).abs() - 1.0)
            })
            .collect();
        let zero = vec![0.0; n];
        let a = 4.0 * amp * f;
        let want = 2.0 * a / p * (2.0 * f * p).sqrt();
        let got = jerk_rms(&tri, &zero, p);
        assert!((got - want).abs() < 0.01 * want, "{got} vs {want}");
        // The sinusoid of the same swing: A ω² / √2 = 1.96 m/s³ against the saw's 7.1.
        assert!(jerk_rms(&sine(n, p, amp, f), &zero, p) < 0.3 * got);
    }

    #[test]
    fn a_ramp_has_no_jerk_and_bad_input_reads_zero() {
        let (n, p) = (1500, 0.01);
        let ramp: Vec<f64> = (0..n).map(|i| 0.1 + 0.3 * i as f64 * p).collect();
        assert!(jerk_rms(&ramp, &ramp, p) < 1e-9);
        assert_eq!(jerk_rms(&vec![0.45; n], &vec![0.0; n], p), 0.0);
        assert_eq!(jerk_rms(&[1.0; 2], &[1.0; 2], 0.01), 0.0);
        assert_eq!(jerk_rms(&[1.0; 5], &[1.0; 5], 0.0), 0.0);
        assert_eq!(jerk_rms(&[1.0; 5], &[1.0; 5], f64::NAN), 0.0);
    }

    #[test]
    fn samples_are_taken_every_n_steps_and_non_finite_reads_zero() {
        let mut s = TwistSamples::new(10);
        for step in 1..=100 {
            s.observe(step, step as f64, 0.0, f64::NAN);
        }
        assert_eq!(s.x_mps.len(), 10);
        assert_eq!(s.x_mps[0], 10.0);
        assert!(s.yaw_radps.iter().all(|v| *v == 0.0));
        assert!((s.period_s(0.001) - 0.01).abs() < 1e-15);
        // x grows linearly: no jerk.
        assert!(s.metrics(0.001).0 < 1e-6);
    }
}

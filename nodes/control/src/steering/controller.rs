//! The steering controller: rate and acceleration limits and the reorientation state machine.
//!
//! ```text
//!            command, small heading change            heading change > threshold, wheels moving
//!  Stopped ──────────────────────────────▶ Driving ───────────────────────────────▶ Decelerating
//!     ▲  │ heading change > threshold        │  ▲ zero command, wheels moving ───────────▶ │
//!     │  ▼                                   │  │                                          │
//!     │ Reorienting ◀────────────────────────┘  └── every change ≤ threshold − hysteresis ─┤
//!     │   │  (wheels stopped, change > threshold)            (and clear of the range edges)│
//!     │   └── committed headings arrived ──▶ Driving        wheels stopped: Reorienting ◀──┘
//!     │       (or, if the latest command needs it: a new, counted Reorienting)
//!     └──────────── zero command (from Reorienting / Decelerating once stopped / Driving)
//!  any ── estop() ──▶ EStopped (zero speed at once, headings held) ── release_estop() ──▶ Stopped
//! ```
//!
//! - **Driving**: each wheel steers toward its target at most `max_steer_rate · dt`; the
//!   drive speeds are those that make each wheel roll with the (possibly scaled) body twist at
//!   its *actual* heading ([`drive_speed_mps`]). The twist is scaled down so that no wheel
//!   exceeds its speed limit, and, with [`SteeringConfig::slow_until_aligned_rad`], by how far
//!   the worst wheel still is from its target. Then all wheel speeds move the *same fraction*
//!   toward their targets, the largest fraction that keeps every wheel within its
//!   acceleration limit: the body motion stays (nearly) rigid while it ramps.
//! - **Decelerating**: headings held, speeds ramped to zero the same way.
//! - **Reorienting**: zero speed, steering toward the headings *committed* when it started;
//!   when every wheel is within [`SteeringConfig::arrival_tolerance_rad`] of them, the latest
//!   command is evaluated again (see below).
//! - **Stopped**: zero speed; headings held (default) or steered home.
//! - **EStopped**: zero speed commanded at once (bypassing the ramp, deliberately), headings
//!   held, commands ignored until [`SteeringController::release_estop`].
//!
//! A reorientation is needed when some wheel's target is more than
//! [`SteeringConfig::reorientation_threshold_rad`] (default 90°) of steering travel away from
//! its heading. With the flip-and-reverse policy and rule 4 below that means the wheel has
//! *no* admissible angle within the threshold, which only happens when the continuous
//! solution left the steering range (the nearest admissible angle of a line is otherwise
//! never more than 90° away). Each such event while the wheels turn counts one
//! reorientation stop.
//!
//! ## Committed reorientations, range-edge and threshold hysteresis
//!
//! A line near ±75° or ±105° sits where the range overlaps itself (±105° spans π + 30°):
//! just on one side it has two admissible angles π apart, just on the other only one. Jitter
//! of the command of a degree or two there flips a wheel's target by π, which the
//! continuation hysteresis of [`SteerBranchPolicy::Continuous`] cannot prevent (the branch it
//! would continue has left the range). Re-targeting every step while reorienting thus made
//! the wheel turn back and forth and never arrive: a live-lock. The rules:
//!
//! 1. **Commit.** Entering Reorienting fixes each wheel's target (its branch) for the whole
//!    reorientation; the command is not looked at until every wheel has arrived, except that
//!    a zero command still stops and [`SteeringController::estop`] still latches. On arrival
//!    the latest command is evaluated with the committed targets as branch memory: Driving if
//!    it needs no reorientation from there, otherwise a new reorientation (counted in
//!    [`SteeringController::reorientations`]; not a new stop, the wheels are already still).
//! 2. **Edge margin at commit.** With the flip-and-reverse policy, a wheel whose target lies
//!    within [`SteeringConfig::edge_margin_rad`] (default 10°) of a range limit is committed
//!    to the other admissible angle of the same line, the one farthest inside the range: the
//!    wheels are stopping anyway, and that branch survives jitter of the line by the margin.
//!    On a range of π + 2o one of the two angles is always ≥ o inside (o = 15° on IRL-1), so
//!    for margins up to o the committed travel is below π + margin, and a reorientation
//!    lasts at most `(π + edge_margin_rad) / max_steer_rate` (2.2 s on IRL-1).
//!    [`SteerBranchPolicy::NearestToHome`] is memoryless, so its targets are committed as
//!    they are (a different branch would only be undone at the next evaluation).
//! 3. **Hysteresis and edge margin on resuming.** Once a reorientation stop is counted, the
//!    deceleration returns to Driving only for a command that every wheel reaches with at
//!    most `reorientation_threshold_rad − reorientation_hysteresis_rad` of steering travel
//!    (90° − 15° = 75° by default, [`SteeringConfig::reorientation_hysteresis_rad`]) *and*
//!    whose every target is at least the edge margin inside its range; otherwise the stop is
//!    carried out (and rule 2 moves the wheel off the edge). Without the edge margin the line
//!    crossing ±75° every other step counted a new stop each time; without the hysteresis a
//!    command jittering around 90° from the wheels did (a target 91.6° away counts a stop,
//!    the next sample's 88.3° abandons it, the next counts again: 3 stops in 0.1 s in the
//!    case CI found). A deceleration for a zero command is not a counted stop and resumes for
//!    any command that needs no reorientation.
//! 4. **No continuation beyond the threshold.** The branch hysteresis of
//!    [`SteerBranchPolicy::Continuous`] keeps the continuation of the previous target while
//!    it is at most `hysteresis_rad` (10°) farther from the heading than the other
//!    admissible angle, so it could keep a target 90–100° away when the other angle of the
//!    same line is within 90°, and force a stop the nearest choice would not need. A wheel
//!    whose target is beyond the reorientation threshold therefore takes the nearest
//!    admissible angle instead when that one is within the threshold (flip-and-reverse
//!    policy only: [`SteerBranchPolicy::NearestToHome`] keeps its home-nearest choice and
//!    its extra reorientations). The wheel then steers toward that angle, which makes it the
//!    nearer and so the sticky one.
//!
//! Why this bounds the cost of jitter: Decelerating holds the headings, so while a counted
//! stop decelerates only the command moves. Say it jitters every rolling line by at most
//! ±j. The wheel that forced the stop had no admissible angle within the threshold `T`
//! (rule 4). An angle of a branch that was in range then moves with its line, by at most
//! 2j, so it cannot come within `T − h` if the hysteresis `h > 2j`; an angle that was out of
//! range and has entered it since is within 2j of its limit, so not clear of the edge if the
//! edge margin is ≥ 2j. The stop is therefore carried out; rule 2 commits every wheel (or
//! leaves it) at least the margin inside its range, where its branch survives the jitter,
//! and on arrival every wheel is within 2j of its line, far from `T`: at most one stop per
//! change of nominal command. The defaults (`h` = 15°, margin 10°) hold for j up to 5°,
//! which the property test `jitter_around_the_threshold_costs_one_stop_per_segment_at_most`
//! checks. (With `NearestToHome` a stop can still be abandoned and counted again where the
//! home-nearest choice flips between the two angles.)
//!
//! Driving itself is unchanged: a wheel may drive on an angle close to its limit or close to
//! the threshold, and the first time jitter pushes its line out of range or beyond the
//! threshold costs one stop, after which rules 2 and 3 keep it on the clear branch. The price
//! of the hysteresis: a command turned more than 90° from the wheels and, before they have
//! stopped, back to between 75° and 90° from them has its stop carried out (the wheels stop
//! and reorient at standstill) where they used to drive on while steering.

use super::geometry::{SteeringGeometry, WHEEL_COUNT, WheelGeometry};
use super::kinematics::{
    SteerBranchPolicy, WheelTarget, candidate_steer_angles, drive_speed_mps, icr_in_base_m,
    wheel_targets,
};
use crate::guidance::Twist2;
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, FRAC_PI_3};

/// Command components are clamped to this magnitude (m/s, rad/s) before anything else: no
/// physical meaning, it only keeps the arithmetic far from overflow.
const COMMAND_CLAMP: f64 = 1e3;

/// The controller's mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum SteeringState {
    /// Following the command.
    Driving,
    /// Ramping wheel speeds to zero, headings held.
    Decelerating,
    /// At zero speed, steering to new headings.
    Reorienting,
    /// Zero speed, no command.
    Stopped,
    /// Emergency stop latched.
    EStopped,
}

/// Options and thresholds of the steering controller, settable at run time (validated).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SteeringConfig {
    /// How a steer angle is chosen among the admissible ones (flip-and-reverse with
    /// hysteresis by default).
    pub branch_policy: SteerBranchPolicy,
    /// Steering travel above which a wheel's new target needs a stop (default π/2).
    pub reorientation_threshold_rad: f64,
    /// Reorienting ends when every wheel is within this of its target.
    pub arrival_tolerance_rad: f64,
    /// At zero command keep the headings (default); otherwise steer to `home_steer_rad`.
    pub hold_headings_at_zero_speed: bool,
    /// Heading the wheels return to when stopped and not holding.
    pub home_steer_rad: f64,
    /// "Slow wheels until steering arrives": scale the body twist by `1 − e / e0` where `e` is
    /// the worst wheel's remaining heading error and `e0` this value (default π/3); `None`
    /// disables.
    pub slow_until_aligned_rad: Option<f64>,
    /// Add `−d ṡ` to each drive speed so an offset wheel rolls around its axis while steering
    /// instead of scrubbing (default off; it bypasses the acceleration ramp).
    pub compensate_steer_rate: bool,
    /// A command whose planar speed is at most this (and yaw rate at most
    /// `zero_angular_radps`) is a zero command.
    pub zero_linear_mps: f64,
    /// See `zero_linear_mps`.
    pub zero_angular_radps: f64,
    /// Range-edge hysteresis (default 10°): a reorientation commits each wheel (with the
    /// flip-and-reverse policy) to an angle at least this far inside its steering range when
    /// the line allows one, and a deceleration for a reorientation is only abandoned for a
    /// command whose every target is this far inside. See the module docs.
    #[serde(default = "default_edge_margin_rad")]
    pub edge_margin_rad: f64,
    /// Hysteresis on `reorientation_threshold_rad` (default 15°, must be in `[0, threshold)`):
    /// a reorientation stop, once counted, is only abandoned for a command every wheel
    /// reaches with at most `threshold − this` of steering travel (75° by default), so
    /// command jitter of up to half this around the threshold cannot count a stop, abandon
    /// it and count the next one. It must exceed the jitter's peak-to-peak swing of a rolling
    /// line (±5° needs > 10°). See the module docs.
    #[serde(default = "default_reorientation_hysteresis_rad")]
    pub reorientation_hysteresis_rad: f64,
}

fn default_edge_margin_rad() -> f64 {
    10f64.to_radians()
}

fn default_reorientation_hysteresis_rad() -> f64 {
    15f64.to_radians()
}

impl Default for SteeringConfig {
    fn default() -> Self {
        SteeringConfig {
            branch_policy: SteerBranchPolicy::default(),
            reorientation_threshold_rad: FRAC_PI_2,
            arrival_tolerance_rad: 0.02,
            hold_headings_at_zero_speed: true,
            home_steer_rad: 0.0,
            slow_until_aligned_rad: Some(FRAC_PI_3),
            compensate_steer_rate: false,
            zero_linear_mps: 1e-4,
            zero_angular_radps: 1e-4,
            edge_margin_rad: default_edge_margin_rad(),
            reorientation_hysteresis_rad: default_reorientation_hysteresis_rad(),
        }
    }
}

/// A steering configuration or initial state that cannot be right.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SteeringConfigError {
    /// The named field is invalid.
    #[error("steering parameter `{field}` {reason}")]
    Invalid {
        /// Field name.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
}

fn check(field: &'static str, ok: bool, v: f64, what: &str) -> Result<(), SteeringConfigError> {
    if ok && v.is_finite() {
        Ok(())
    } else {
        Err(SteeringConfigError::Invalid {
            field,
            reason: format!("must be finite and {what}, is {v}"),
        })
    }
}

impl SteeringConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), SteeringConfigError> {
        match self.branch_policy {
            SteerBranchPolicy::Continuous { hysteresis_rad: h } => {
                check("branch_policy.hysteresis_rad", h >= 0.0, h, ">= 0")?
            }
            SteerBranchPolicy::NearestToHome { home_rad: h } => {
                check("branch_policy.home_rad", true, h, "")?
            }
        }
        let t = self.reorientation_threshold_rad;
        check("reorientation_threshold_rad", t > 0.0, t, "> 0")?;
        let a = self.arrival_tolerance_rad;
        check(
            "arrival_tolerance_rad",
            a > 0.0 && a < t,
            a,
            "in (0, threshold)",
        )?;
        check("home_steer_rad", true, self.home_steer_rad, "")?;
        if let Some(e) = self.slow_until_aligned_rad {
            check("slow_until_aligned_rad", e > 0.0, e, "> 0")?;
        }
        check(
            "zero_linear_mps",
            self.zero_linear_mps >= 0.0,
            self.zero_linear_mps,
            ">= 0",
        )?;
        let z = self.zero_angular_radps;
        check("zero_angular_radps", z >= 0.0, z, ">= 0")?;
        let m = self.edge_margin_rad;
        check("edge_margin_rad", m >= 0.0, m, ">= 0")?;
        let h = self.reorientation_hysteresis_rad;
        check(
            "reorientation_hysteresis_rad",
            h >= 0.0 && h < t,
            h,
            "in [0, reorientation_threshold_rad)",
        )
    }
}

/// What one wheel module is told to do this step.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct WheelSetpoint {
    /// Steer angle, always inside the wheel's range.
    pub steer_rad: f64,
    /// Steering speed over this step (`Δs / dt`), within the rate limit.
    pub steer_rate_radps: f64,
    /// Drive speed at the contact point along `t(steer)`, within the speed limit.
    pub drive_mps: f64,
}

/// The result of one steering step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SteeringOutput {
    /// Setpoints for the four wheel modules, in description order. Always finite.
    pub wheels: [WheelSetpoint; WHEEL_COUNT],
    /// The state after this step.
    pub state: SteeringState,
    /// ICR of the (sanitised) command in `{B}`; `None` for a translation or zero command.
    pub icr_in_base_m: Option<Vector2<f64>>,
    /// Fraction of the commanded twist the wheel speeds aim for (speed limit and
    /// slow-until-aligned; the acceleration ramp comes on top). 0 when not driving.
    pub body_scale: f64,
    /// The command was not finite and was taken as zero.
    pub command_rejected: bool,
    /// `dt_s` was not finite and positive: nothing moved.
    pub dt_rejected: bool,
    /// Reorientation stops so far (the wheels had to stop while moving).
    pub reorientation_stops: u64,
}

/// The AZIMUT-3 steering controller. Its notion of the wheels' state is its own previous
/// setpoints (the modules track them); start it from measured headings with
/// [`SteeringController::with_headings`].
#[derive(Debug, Clone)]
pub struct SteeringController {
    geometry: SteeringGeometry,
    config: SteeringConfig,
    state: SteeringState,
    steer_rad: [f64; WHEEL_COUNT],
    drive_mps: [f64; WHEEL_COUNT],
    previous_target_rad: [f64; WHEEL_COUNT],
    /// The headings a reorientation in progress steers to (see the module docs).
    committed_rad: [f64; WHEEL_COUNT],
    stop_counted: bool,
    reorientation_stops: u64,
    reorientations: u64,
}

impl SteeringController {
    /// A stopped controller with every heading at 0 (clamped into range).
    pub fn new(
        geometry: SteeringGeometry,
        config: SteeringConfig,
    ) -> Result<Self, SteeringConfigError> {
        let steer = std::array::from_fn(|i| geometry.wheels()[i].clamp_steer(0.0));
        Self::with_headings(geometry, config, steer)
    }

    /// A stopped controller starting from the given (e.g. measured) headings, which must be
    /// finite and in range.
    pub fn with_headings(
        geometry: SteeringGeometry,
        config: SteeringConfig,
        steer_rad: [f64; WHEEL_COUNT],
    ) -> Result<Self, SteeringConfigError> {
        config.validate()?;
        for (w, s) in geometry.wheels().iter().zip(steer_rad) {
            check("steer_rad", w.in_range(s), s, "inside the steering range")?;
        }
        Ok(SteeringController {
            geometry,
            config,
            state: SteeringState::Stopped,
            steer_rad,
            drive_mps: [0.0; WHEEL_COUNT],
            previous_target_rad: steer_rad,
            committed_rad: steer_rad,
            stop_counted: false,
            reorientation_stops: 0,
            reorientations: 0,
        })
    }

    /// The wheel layout.
    pub fn geometry(&self) -> &SteeringGeometry {
        &self.geometry
    }

    /// The options in force.
    pub fn config(&self) -> &SteeringConfig {
        &self.config
    }

    /// Replaces the options if valid; on error the old ones stay.
    pub fn set_config(&mut self, config: SteeringConfig) -> Result<(), SteeringConfigError> {
        config.validate()?;
        self.config = config;
        Ok(())
    }

    /// The current state.
    pub fn state(&self) -> SteeringState {
        self.state
    }

    /// Reorientation stops so far: a reorientation became necessary while the wheels turned.
    pub fn reorientation_stops(&self) -> u64 {
        self.reorientation_stops
    }

    /// Entries into [`SteeringState::Reorienting`], including those from standstill.
    pub fn reorientations(&self) -> u64 {
        self.reorientations
    }

    /// Current steer setpoints.
    pub fn steer_rad(&self) -> &[f64; WHEEL_COUNT] {
        &self.steer_rad
    }

    /// Current drive setpoints (kinematic part, without steer-rate compensation).
    pub fn drive_mps(&self) -> &[f64; WHEEL_COUNT] {
        &self.drive_mps
    }

    /// Latches the emergency stop: zero speed from the next output on, headings held.
    pub fn estop(&mut self) {
        self.state = SteeringState::EStopped;
        self.drive_mps = [0.0; WHEEL_COUNT];
        self.stop_counted = false;
    }

    /// Leaves the emergency stop for Stopped; motion needs a fresh command.
    pub fn release_estop(&mut self) {
        if self.state == SteeringState::EStopped {
            self.enter_stopped();
        }
    }

    /// One control step toward `command` over `dt_s`.
    pub fn step(&mut self, command: &Twist2, dt_s: f64) -> SteeringOutput {
        let dt_rejected = !(dt_s.is_finite() && dt_s > 0.0);
        let dt = if dt_rejected { 0.0 } else { dt_s };
        let (cmd, command_rejected) = self.sanitise(command);
        let steer_before = self.steer_rad;
        if self.state == SteeringState::EStopped {
            self.drive_mps = [0.0; WHEEL_COUNT];
        }
        let targets = (self.state != SteeringState::EStopped && !self.is_zero(&cmd)).then(|| {
            let mut t = wheel_targets(
                &self.geometry,
                &cmd,
                &self.steer_rad,
                &self.previous_target_rad,
                self.config.branch_policy,
            );
            self.prefer_within_threshold(&cmd, &mut t);
            t
        });
        self.transition(targets.as_ref());
        // While reorienting the branch memory is the committed targets (set by `commit`).
        if let Some(t) = &targets
            && self.state != SteeringState::Reorienting
        {
            self.previous_target_rad = t.map(|w| w.steer_rad);
        }
        let body_scale = match (self.state, &targets) {
            (SteeringState::Driving, Some(t)) => self.drive(&cmd, t, dt),
            (SteeringState::Reorienting, Some(_)) => {
                let committed = self.committed_rad;
                self.steer_toward(&committed, dt);
                0.0
            }
            (SteeringState::Stopped, _) if !self.config.hold_headings_at_zero_speed => {
                let home = std::array::from_fn(|i| {
                    self.geometry.wheels()[i].clamp_steer(self.config.home_steer_rad)
                });
                self.steer_toward(&home, dt);
                self.previous_target_rad = self.steer_rad;
                0.0
            }
            (SteeringState::Decelerating, _) | (SteeringState::Driving, None) => {
                self.ramp_speeds_to(&[0.0; WHEEL_COUNT], dt);
                0.0
            }
            _ => 0.0,
        };
        SteeringOutput {
            wheels: self.setpoints(&steer_before, dt),
            state: self.state,
            icr_in_base_m: if targets.is_some() {
                icr_in_base_m(&cmd)
            } else {
                None
            },
            body_scale,
            command_rejected,
            dt_rejected,
            reorientation_stops: self.reorientation_stops,
        }
    }

    /// Non-finite → zero (rejected); components clamped to a sane magnitude.
    fn sanitise(&self, c: &Twist2) -> (Twist2, bool) {
        if !c.is_finite() {
            return (Twist2::ZERO, true);
        }
        let k = |v: f64| v.clamp(-COMMAND_CLAMP, COMMAND_CLAMP);
        (Twist2::new(k(c.x_mps), k(c.y_mps), k(c.yaw_radps)), false)
    }

    fn is_zero(&self, c: &Twist2) -> bool {
        c.linear_speed_mps() <= self.config.zero_linear_mps
            && c.yaw_radps.abs() <= self.config.zero_angular_radps
    }

    fn moving(&self) -> bool {
        self.drive_mps.iter().any(|u| *u != 0.0)
    }

    /// Largest remaining steering travel to the targets.
    fn max_error(&self, t: &[WheelTarget; WHEEL_COUNT]) -> f64 {
        t.iter()
            .zip(self.steer_rad)
            .map(|(w, s)| (w.steer_rad - s).abs())
            .fold(0.0, f64::max)
    }

    fn enter_stopped(&mut self) {
        self.state = SteeringState::Stopped;
        self.stop_counted = false;
        self.previous_target_rad = self.steer_rad;
    }

    /// Starts a reorientation (counted in [`Self::reorientations`]) to `targets`, committed.
    fn enter_reorienting(&mut self, targets: &[WheelTarget; WHEEL_COUNT]) {
        self.reorientations += 1;
        self.state = SteeringState::Reorienting;
        self.commit(targets);
    }

    /// Fixes the headings the reorientation steers to until they are reached. With the
    /// flip-and-reverse policy a wheel whose target is within `edge_margin_rad` of a range
    /// limit takes the admissible angle of the same line farthest inside the range instead
    /// (the wheels are stopping anyway, and that branch survives jitter of the line).
    fn commit(&mut self, targets: &[WheelTarget; WHEEL_COUNT]) {
        let edge_aware = matches!(
            self.config.branch_policy,
            SteerBranchPolicy::Continuous { .. }
        );
        let margin = self.config.edge_margin_rad;
        for (i, (w, t)) in self.geometry.wheels().iter().zip(targets).enumerate() {
            let mut s = t.steer_rad;
            if edge_aware && t.heading_defined && edge_clearance(w, s) < margin {
                s = candidate_steer_angles(w, s)
                    .max_by(|a, b| edge_clearance(w, *a).total_cmp(&edge_clearance(w, *b)))
                    .unwrap_or(s);
            }
            self.committed_rad[i] = w.clamp_steer(s);
        }
        self.previous_target_rad = self.committed_rad;
    }

    /// Rule 4 of the module docs: with the flip-and-reverse policy, a wheel whose target (the
    /// continuation kept by the branch hysteresis) is more than the reorientation threshold
    /// away from its heading takes the nearest admissible angle of the same line instead if
    /// that one is within the threshold. A reorientation is then needed only when some wheel
    /// has no admissible angle within the threshold at all.
    fn prefer_within_threshold(&self, cmd: &Twist2, targets: &mut [WheelTarget; WHEEL_COUNT]) {
        if !matches!(
            self.config.branch_policy,
            SteerBranchPolicy::Continuous { .. }
        ) {
            return;
        }
        let limit = self.config.reorientation_threshold_rad;
        for ((w, t), s) in self
            .geometry
            .wheels()
            .iter()
            .zip(targets)
            .zip(self.steer_rad)
        {
            if !t.heading_defined || (t.steer_rad - s).abs() <= limit {
                continue;
            }
            let within = candidate_steer_angles(w, t.steer_rad)
                .filter(|c| (c - s).abs() <= limit)
                .min_by(|a, b| (a - s).abs().total_cmp(&(b - s).abs()));
            if let Some(c) = within {
                t.steer_rad = c;
                t.drive_mps = drive_speed_mps(w, cmd, c);
            }
        }
    }

    /// A counted reorientation stop may be abandoned for these targets (rule 3 of the module
    /// docs): every wheel is within `reorientation_threshold_rad − reorientation_hysteresis_rad`
    /// of its target and every target is clear of the range edges.
    fn may_abandon_stop(&self, targets: &[WheelTarget; WHEEL_COUNT]) -> bool {
        let resume_below =
            self.config.reorientation_threshold_rad - self.config.reorientation_hysteresis_rad;
        self.max_error(targets) <= resume_below && self.clear_of_range_edges(targets)
    }

    /// Every wheel's target is at least `edge_margin_rad` inside its range (or undefined):
    /// jitter of the command within that margin cannot force a flip.
    fn clear_of_range_edges(&self, targets: &[WheelTarget; WHEEL_COUNT]) -> bool {
        self.geometry.wheels().iter().zip(targets).all(|(w, t)| {
            !t.heading_defined || edge_clearance(w, t.steer_rad) >= self.config.edge_margin_rad
        })
    }

    fn enter_driving(&mut self) {
        self.state = SteeringState::Driving;
        self.stop_counted = false;
    }

    /// The state machine's transitions, evaluated at the start of a step.
    fn transition(&mut self, targets: Option<&[WheelTarget; WHEEL_COUNT]>) {
        use SteeringState::*;
        let error = targets.map(|t| self.max_error(t));
        let needs_reorientation =
            error.is_some_and(|e| e > self.config.reorientation_threshold_rad);
        match (self.state, targets) {
            (EStopped, _) => {}
            (Stopped | Reorienting, None) => self.enter_stopped(),
            (Driving | Decelerating, None) => {
                if self.moving() {
                    self.state = Decelerating;
                } else {
                    self.enter_stopped();
                }
            }
            (Stopped, Some(t)) => {
                if needs_reorientation {
                    self.enter_reorienting(t);
                } else {
                    self.enter_driving();
                }
            }
            (Reorienting, Some(t)) => {
                // Committed: the command is only looked at again once the wheels arrived.
                let arrived = self
                    .committed_rad
                    .iter()
                    .zip(self.steer_rad)
                    .all(|(c, s)| (c - s).abs() <= self.config.arrival_tolerance_rad);
                if arrived {
                    if needs_reorientation {
                        self.enter_reorienting(t);
                    } else {
                        self.enter_driving();
                    }
                }
            }
            (Driving | Decelerating, Some(t)) => {
                // A deceleration for a reorientation is abandoned only for a command that
                // jitter cannot immediately turn back into one: well within the threshold
                // (hysteresis) and clear of the range edges.
                let resume = !needs_reorientation
                    && (self.state == Driving || !self.stop_counted || self.may_abandon_stop(t));
                if resume {
                    self.enter_driving();
                } else if needs_reorientation && self.moving() {
                    if !self.stop_counted {
                        self.reorientation_stops += 1;
                        self.stop_counted = true;
                    }
                    self.state = Decelerating;
                } else if self.moving() {
                    self.state = Decelerating;
                } else {
                    self.enter_reorienting(t);
                }
            }
        }
    }

    /// Driving: steer (rate-limited), then set speeds for the scaled twist at the new
    /// headings, speed-limited and acceleration-ramped. Returns the body scale.
    fn drive(&mut self, cmd: &Twist2, t: &[WheelTarget; WHEEL_COUNT], dt: f64) -> f64 {
        self.steer_toward(&t.map(|w| w.steer_rad), dt);
        let align = match self.config.slow_until_aligned_rad {
            Some(e0) => (1.0 - self.max_error(t) / e0).clamp(0.0, 1.0),
            None => 1.0,
        };
        let twist = cmd.scaled(align);
        let wheels = self.geometry.wheels();
        let mut u: [f64; WHEEL_COUNT] =
            std::array::from_fn(|i| drive_speed_mps(&wheels[i], &twist, self.steer_rad[i]));
        let speed_scale = wheels
            .iter()
            .zip(u)
            .map(|(w, ui)| fraction(w.max_drive_speed_mps, ui.abs()))
            .fold(1.0, f64::min);
        for ui in &mut u {
            *ui *= speed_scale;
        }
        for (ui, w) in u.iter_mut().zip(wheels) {
            *ui = ui.clamp(-w.max_drive_speed_mps, w.max_drive_speed_mps);
        }
        self.ramp_speeds_to(&u, dt);
        align * speed_scale
    }

    /// Moves every wheel's speed the same fraction toward `target`: the largest that keeps
    /// each within `max_drive_accel · dt`.
    fn ramp_speeds_to(&mut self, target: &[f64; WHEEL_COUNT], dt: f64) {
        let wheels = self.geometry.wheels();
        let lambda = (0..WHEEL_COUNT)
            .map(|i| {
                fraction(
                    wheels[i].max_drive_accel_mps2 * dt,
                    (target[i] - self.drive_mps[i]).abs(),
                )
            })
            .fold(1.0, f64::min);
        for (u, t) in self.drive_mps.iter_mut().zip(target) {
            *u = if lambda >= 1.0 {
                *t
            } else {
                *u + lambda * (*t - *u)
            };
        }
    }

    /// Each wheel steers toward its target by at most `max_steer_rate · dt`, staying in range.
    fn steer_toward(&mut self, target: &[f64; WHEEL_COUNT], dt: f64) {
        for (i, w) in self.geometry.wheels().iter().enumerate() {
            let step = w.max_steer_rate_radps * dt;
            let s = self.steer_rad[i] + (target[i] - self.steer_rad[i]).clamp(-step, step);
            self.steer_rad[i] = w.clamp_steer(s);
        }
    }

    fn setpoints(
        &self,
        steer_before: &[f64; WHEEL_COUNT],
        dt: f64,
    ) -> [WheelSetpoint; WHEEL_COUNT] {
        let wheels = self.geometry.wheels();
        std::array::from_fn(|i| {
            let w = &wheels[i];
            let rate = if dt > 0.0 {
                ((self.steer_rad[i] - steer_before[i]) / dt)
                    .clamp(-w.max_steer_rate_radps, w.max_steer_rate_radps)
            } else {
                0.0
            };
            let mut drive = self.drive_mps[i];
            if self.config.compensate_steer_rate && self.state != SteeringState::EStopped {
                drive -= w.contact_offset_m * rate;
            }
            WheelSetpoint {
                steer_rad: self.steer_rad[i],
                steer_rate_radps: rate,
                drive_mps: drive.clamp(-w.max_drive_speed_mps, w.max_drive_speed_mps),
            }
        })
    }
}

/// Distance of `steer_rad` from the nearer end of the wheel's steering range.
fn edge_clearance(w: &WheelGeometry, steer_rad: f64) -> f64 {
    (steer_rad - w.steer_min_rad).min(w.steer_max_rad - steer_rad)
}

/// `min(1, limit / demand)`, 1 for a zero demand.
fn fraction(limit: f64, demand: f64) -> f64 {
    if demand <= limit { 1.0 } else { limit / demand }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::steering::WheelGeometry;
    use handguide_protocol::robot::RobotDescription;
    use proptest::prelude::*;

    const DT: f64 = 0.01;

    fn controller(config: SteeringConfig) -> SteeringController {
        let g = SteeringGeometry::from_description(&RobotDescription::irl1().base).unwrap();
        SteeringController::new(g, config).unwrap()
    }

    /// Twist turning about `icr` at `yaw_radps`: `v = −ω ẑ × icr`.
    fn about(icr: [f64; 2], yaw_radps: f64) -> Twist2 {
        Twist2::new(yaw_radps * icr[1], -yaw_radps * icr[0], yaw_radps)
    }

    /// Steps `n` times, asserting the per-step limits, and returns the outputs.
    fn run(c: &mut SteeringController, cmd: Twist2, n: usize) -> Vec<SteeringOutput> {
        let wheels = c.geometry().wheels().clone();
        let mut prev = (*c.steer_rad(), *c.drive_mps());
        (0..n)
            .map(|_| {
                let out = c.step(&cmd, DT);
                assert_limits(&wheels, &prev, &out, DT);
                prev = (
                    out.wheels.map(|w| w.steer_rad),
                    out.wheels.map(|w| w.drive_mps),
                );
                out
            })
            .collect()
    }

    fn assert_limits(
        wheels: &[WheelGeometry; 4],
        prev: &([f64; 4], [f64; 4]),
        out: &SteeringOutput,
        dt: f64,
    ) {
        for (i, (w, s)) in wheels.iter().zip(out.wheels).enumerate() {
            assert!(
                s.steer_rad.is_finite()
                    && s.drive_mps.is_finite()
                    && s.steer_rate_radps.is_finite()
            );
            assert!(w.in_range(s.steer_rad), "{out:?}");
            assert!(s.drive_mps.abs() <= w.max_drive_speed_mps);
            assert!((s.steer_rad - prev.0[i]).abs() <= w.max_steer_rate_radps * dt + 1e-12);
            if out.state != SteeringState::EStopped {
                assert!(
                    (s.drive_mps - prev.1[i]).abs() <= w.max_drive_accel_mps2 * dt + 1e-12,
                    "wheel {i}: {} -> {} in {out:?}",
                    prev.1[i],
                    s.drive_mps
                );
            }
        }
    }

    fn exact(c: &SteeringController, cmd: &Twist2) -> [WheelTarget; 4] {
        let s = *c.steer_rad();
        wheel_targets(c.geometry(), cmd, &s, &s, c.config().branch_policy)
    }

    fn assert_at_exact_solution(c: &SteeringController, cmd: &Twist2) {
        for (i, t) in exact(c, cmd).iter().enumerate() {
            assert!((c.steer_rad()[i] - t.steer_rad).abs() < 1e-9);
            assert!((c.drive_mps()[i] - t.drive_mps).abs() < 1e-9);
        }
    }

    #[test]
    fn an_icr_jump_across_the_range_boundary_costs_exactly_one_stop() {
        let mut c = controller(SteeringConfig::default());
        // ICR 0.30 m left of centre: the front-left wheel steers to ~62°.
        let before = about([0.0, 0.30], 0.3);
        let outs = run(&mut c, before, 400);
        assert!(outs.iter().all(|o| o.state == SteeringState::Driving));
        assert_eq!(c.reorientation_stops(), 0);
        assert_at_exact_solution(&c, &before);
        let fl_before = c.steer_rad()[0];
        assert!((fl_before.to_degrees() - 62.4).abs() < 0.1);

        // ICR 0.10 m left: the front-left line is at ~113°, outside ±105°: a ~129° turn.
        let after = about([0.0, 0.10], 0.3);
        let outs = run(&mut c, after, 600);
        let states: Vec<SteeringState> = outs.iter().map(|o| o.state).collect();
        let mut phases = states.clone();
        phases.dedup();
        use SteeringState::*;
        assert_eq!(
            phases,
            vec![Decelerating, Reorienting, Driving],
            "{phases:?}"
        );
        assert_eq!(c.reorientation_stops(), 1);
        assert_eq!(c.reorientations(), 1);
        for o in outs.iter().filter(|o| o.state == Decelerating) {
            assert_eq!(
                o.wheels[0].steer_rad, fl_before,
                "headings held while decelerating"
            );
        }
        for o in outs.iter().filter(|o| o.state == Reorienting) {
            assert!(
                o.wheels.iter().all(|w| w.drive_mps == 0.0),
                "zero speed while reorienting"
            );
        }
        assert_at_exact_solution(&c, &after);
        assert!((c.steer_rad()[0].to_degrees() + 66.8).abs() < 0.1);
        // Going back needs a stop again (the rear-left wheel crosses back): one more.
        run(&mut c, before, 600);
        assert_eq!(c.reorientation_stops(), 2);
    }

    #[test]
    fn continuous_commands_trigger_no_reorientation() {
        let mut c = controller(SteeringConfig::default());
        // Forward at 0.3 m/s sweeping the yaw rate from -0.5 to +0.5 rad/s (the ICR goes
        // from the right, through infinity, to the left), then reversing through zero.
        for k in 0..=200 {
            let w = -0.5 + k as f64 * 0.005;
            run(&mut c, Twist2::new(0.3, 0.05, w), 5);
        }
        // Reversing through zero along a fixed ICR: the lines stay, the speeds change sign.
        for k in 0..=200 {
            let v = 0.3 - k as f64 * 0.003;
            run(&mut c, Twist2::new(v, 0.3 * v, 0.05 * v), 5);
        }
        // ICR sliding along the left side at a fixed yaw rate.
        for k in 0..=200 {
            let y = 0.35 + k as f64 * 0.01;
            run(&mut c, about([0.1, y], -0.3), 5);
        }
        assert_eq!(c.reorientation_stops(), 0);
        assert_eq!(c.reorientations(), 0);
    }

    #[test]
    fn zero_command_decelerates_and_keeps_headings() {
        let mut c = controller(SteeringConfig::default());
        run(&mut c, Twist2::new(0.3, 0.1, 0.2), 300);
        let headings = *c.steer_rad();
        let outs = run(&mut c, Twist2::ZERO, 300);
        assert!(
            outs.iter()
                .all(|o| o.wheels.map(|w| w.steer_rad) == headings)
        );
        assert_eq!(outs.last().map(|o| o.state), Some(SteeringState::Stopped));
        assert_eq!(*c.drive_mps(), [0.0; 4]);
        assert_eq!(c.reorientation_stops(), 0);

        // Not holding: the wheels return home at zero speed.
        let cfg = SteeringConfig {
            hold_headings_at_zero_speed: false,
            ..SteeringConfig::default()
        };
        c.set_config(cfg).unwrap();
        let outs = run(&mut c, Twist2::ZERO, 300);
        assert!(
            outs.iter()
                .all(|o| o.wheels.iter().all(|w| w.drive_mps == 0.0))
        );
        assert!(c.steer_rad().iter().all(|s| *s == 0.0));
    }

    #[test]
    fn estop_latches_zero_speed_and_holds_headings() {
        let mut c = controller(SteeringConfig::default());
        let cmd = Twist2::new(0.4, 0.0, 0.1);
        run(&mut c, cmd, 200);
        let headings = *c.steer_rad();
        c.estop();
        for _ in 0..100 {
            let o = c.step(&cmd, DT);
            assert_eq!(o.state, SteeringState::EStopped);
            assert!(o.wheels.iter().all(|w| w.drive_mps == 0.0));
            assert_eq!(o.wheels.map(|w| w.steer_rad), headings);
        }
        c.release_estop();
        assert_eq!(c.state(), SteeringState::Stopped);
        let outs = run(&mut c, cmd, 300);
        assert_eq!(outs.last().map(|o| o.state), Some(SteeringState::Driving));
        assert_at_exact_solution(&c, &cmd);
    }

    #[test]
    fn slow_until_aligned_keeps_the_body_still_until_the_wheels_turn() {
        let mut c = controller(SteeringConfig::default());
        // From headings 0 to a 40° diagonal: below the threshold, so no reorientation, but
        // the body waits for the wheels.
        let cmd = Twist2::new(0.3, 0.3 * 40f64.to_radians().tan(), 0.0);
        let outs = run(&mut c, cmd, 200);
        assert_eq!(c.reorientations(), 0);
        let scales: Vec<f64> = outs.iter().map(|o| o.body_scale).collect();
        assert!(scales.windows(2).all(|w| w[1] >= w[0]));
        assert!(scales[0] < 0.4 && *scales.last().unwrap_or(&0.0) == 1.0);
        assert_at_exact_solution(&c, &cmd);
    }

    #[test]
    fn from_standstill_a_large_turn_reorients_without_counting_a_stop() {
        let mut c = controller(SteeringConfig::default());
        // Spin on the spot: the corner wheels' lines are at about ±48° and ±132°; with flips
        // all within 48° of 0, so no reorientation at all.
        run(&mut c, Twist2::new(0.0, 0.0, 0.4), 300);
        assert_eq!(c.reorientations(), 0);
        // Now a straight sideways-backward diagonal at 100°: each wheel flips to -80° (reverse).
        let mut c = controller(SteeringConfig::default());
        let d = 100f64.to_radians();
        let cmd = Twist2::new(0.2 * d.cos(), 0.2 * d.sin(), 0.0);
        run(&mut c, cmd, 300);
        assert!(
            c.steer_rad()
                .iter()
                .all(|s| (s.to_degrees() + 80.0).abs() < 1e-9)
        );
        assert!(c.drive_mps().iter().all(|u| (u + 0.2).abs() < 1e-9));
        // A heading 95° away from standstill (threshold 90°) reorients, counted as such
        // but not as a stop.
        let cfg = SteeringConfig {
            branch_policy: SteerBranchPolicy::NearestToHome { home_rad: 1.8 },
            ..SteeringConfig::default()
        };
        let mut c = controller(cfg);
        let d = 95f64.to_radians();
        let cmd = Twist2::new(0.2 * d.cos(), 0.2 * d.sin(), 0.0);
        run(&mut c, cmd, 300);
        assert_eq!((c.reorientations(), c.reorientation_stops()), (1, 0));
        assert_at_exact_solution(&c, &cmd);
    }

    #[test]
    fn config_and_initial_headings_are_validated() {
        let g = SteeringGeometry::from_description(&RobotDescription::irl1().base).unwrap();
        let cfg = SteeringConfig {
            reorientation_threshold_rad: f64::NAN,
            ..SteeringConfig::default()
        };
        assert!(SteeringController::new(g.clone(), cfg).is_err());
        let cfg = SteeringConfig {
            arrival_tolerance_rad: 2.0,
            ..SteeringConfig::default()
        };
        assert!(SteeringController::new(g.clone(), cfg).is_err());
        let bad = [0.0, 0.0, 2.5, 0.0];
        assert!(SteeringController::with_headings(g, SteeringConfig::default(), bad).is_err());
        let mut c = controller(SteeringConfig::default());
        let cfg = SteeringConfig {
            slow_until_aligned_rad: Some(-1.0),
            ..SteeringConfig::default()
        };
        assert!(c.set_config(cfg).is_err());
        assert_eq!(*c.config(), SteeringConfig::default());
    }

    /// The front-left wheel's steering axis rotated by `delta_rad` about `icr`'s partner:
    /// the ICR `c(δ) = r_s − R(δ) (r_s − c₀)`, so that the front-left rolling line is the
    /// nominal one turned by exactly `δ` (the other wheels move a little too).
    fn about_rotated_for_front_left(
        c: &SteeringController,
        icr: [f64; 2],
        delta_rad: f64,
        yaw_radps: f64,
    ) -> Twist2 {
        let r = c.geometry().wheels()[0].steer_axis_in_base_m;
        let d = r - Vector2::new(icr[0], icr[1]);
        let (sin, cos) = delta_rad.sin_cos();
        let rd = Vector2::new(cos * d.x - sin * d.y, sin * d.x + cos * d.y);
        let c = r - rd;
        about([c.x, c.y], yaw_radps)
    }

    /// ICR at which the front-left rolling line is at +75°, i.e. its flipped angle −105° sits
    /// exactly on the range limit (the other wheels' lines are well inside the range).
    fn front_left_edge_icr(c: &SteeringController) -> [f64; 2] {
        let r = c.geometry().wheels()[0].steer_axis_in_base_m;
        let line = 75f64.to_radians();
        // v_s = ω ẑ × (r − c) ∥ (cos ℓ, sin ℓ)  ⇔  r − c = k (sin ℓ, −cos ℓ).
        let k = 0.3;
        [r.x - k * line.sin(), r.y + k * line.cos()]
    }

    /// What happened after the command switched to the jittering edge command.
    #[derive(Debug)]
    struct EdgeRun {
        /// From the switch until the controller is Driving for good (None: it never is).
        recover_s: Option<f64>,
        /// Longest uninterrupted stretch in Reorienting.
        longest_reorienting_s: f64,
        stops: u64,
        reorientations: u64,
    }

    /// For `seconds` at 100 Hz, commands the front-left-at-the-edge ICR turned so that the
    /// front-left line is at `75° + centre_deg`, jittered uniformly by ±`jitter_deg`.
    fn jitter_at_the_edge(
        c: &mut SteeringController,
        centre_deg: f64,
        jitter_deg: f64,
        seed: u64,
        seconds: f64,
    ) -> EdgeRun {
        use rand::{Rng, SeedableRng};
        let (stops0, reor0) = (c.reorientation_stops(), c.reorientations());
        let icr = front_left_edge_icr(c);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let wheels = c.geometry().wheels().clone();
        let mut prev = (*c.steer_rad(), *c.drive_mps());
        let n = (seconds / DT).round() as usize;
        let (mut last_not_driving, mut streak, mut longest) = (None, 0usize, 0usize);
        for k in 0..n {
            let delta = (centre_deg + rng.random_range(-jitter_deg..=jitter_deg)).to_radians();
            let cmd = about_rotated_for_front_left(c, icr, delta, 0.3);
            let out = c.step(&cmd, DT);
            assert_limits(&wheels, &prev, &out, DT);
            prev = (
                out.wheels.map(|w| w.steer_rad),
                out.wheels.map(|w| w.drive_mps),
            );
            if out.state != SteeringState::Driving {
                last_not_driving = Some(k);
            }
            if out.state == SteeringState::Reorienting {
                streak += 1;
                longest = longest.max(streak);
            } else {
                streak = 0;
            }
        }
        EdgeRun {
            recover_s: match last_not_driving {
                None => Some(0.0),
                Some(k) if k + 1 < n => Some((k + 1) as f64 * DT),
                Some(_) => None,
            },
            longest_reorienting_s: longest as f64 * DT,
            stops: c.reorientation_stops() - stops0,
            reorientations: c.reorientations() - reor0,
        }
    }

    #[test]
    fn jitter_at_the_range_edge_while_reorienting_does_not_live_lock() {
        // Prelude: ICR 0.10 m left, the front-left wheel at −66.8°. Then its line at 75° ± 2°
        // (the switch needs a stop anyway: the rear-left wheel turns 126°). At > 75° the
        // front-left's nearest angle is line − 180° ≈ −103° (36° away), at < 75° that one is
        // out of range and the only angle is 140° away. While the wheels turn at standstill
        // its line keeps crossing 75°.
        // Before the fix: 7 seeds of 8 never left Reorienting (9.84 s of 10 s), the 8th
        // chattered Driving ⇄ Decelerating for 102 stops. After: Driving again in 1.8 s.
        for seed in 0..8 {
            let mut c = controller(SteeringConfig::default());
            run(&mut c, about([0.0, 0.10], 0.3), 400);
            let r = jitter_at_the_edge(&mut c, 0.0, 2.0, seed, 10.0);
            let recover = r.recover_s.unwrap_or(f64::INFINITY);
            assert!(recover < 3.0, "seed {seed}: {r:?}");
            assert!(
                r.longest_reorienting_s < reorientation_bound_s(&c),
                "seed {seed}: {r:?}"
            );
            assert!(r.stops <= 1 && r.reorientations <= 2, "seed {seed}: {r:?}");
            // Once the wheel has committed to the branch clear of the limit it stays there.
            assert!(
                c.steer_rad()[0] > 1.0 && c.state() == SteeringState::Driving,
                "seed {seed}: {r:?} {:?}",
                c.steer_rad()
            );
        }
    }

    /// The longest a reorientation may take: `(π + edge margin) / max_steer_rate` (the
    /// committed travel is below `π + margin`), plus a few steps.
    fn reorientation_bound_s(c: &SteeringController) -> f64 {
        let rate = c
            .geometry()
            .wheels()
            .iter()
            .map(|w| w.max_steer_rate_radps)
            .fold(f64::INFINITY, f64::min);
        (std::f64::consts::PI + c.config().edge_margin_rad) / rate + 5.0 * DT
    }

    #[test]
    fn a_wheel_parked_at_the_range_edge_costs_one_stop_under_jitter() {
        let g = SteeringGeometry::from_description(&RobotDescription::irl1().base).unwrap();
        let probe = controller(SteeringConfig::default());
        let steady = about_rotated_for_front_left(
            &probe,
            front_left_edge_icr(&probe),
            4f64.to_radians(),
            0.3,
        );
        // Start at the exact solution for the front-left line at 79° with that wheel at
        // −101°, 4° from its limit (the others nearest 0).
        let from = [-1.7, 0.0, 0.0, 0.0];
        let start = wheel_targets(&g, &steady, &from, &from, SteerBranchPolicy::default())
            .map(|t| t.steer_rad);
        assert!((start[0].to_degrees() + 101.0).abs() < 1e-6);
        for seed in 0..8 {
            let mut c =
                SteeringController::with_headings(g.clone(), SteeringConfig::default(), start)
                    .unwrap();
            // Line steady at 79°: it drives on there, no stop.
            let r = jitter_at_the_edge(&mut c, 4.0, 0.0, seed, 3.0);
            assert_eq!((r.stops, r.reorientations, r.recover_s), (0, 0, Some(0.0)));
            assert!((c.steer_rad()[0].to_degrees() + 101.0).abs() < 1e-6);
            // Now 76° ± 3°: the first sample under 75° forces a stop. Jitter back over 75°
            // does not abandon it (the −10x° angle is inside the edge margin); the wheel
            // commits to the +7x° angle, clear of the limit, and stays there.
            let r = jitter_at_the_edge(&mut c, 1.0, 3.0, seed, 10.0);
            assert_eq!((r.stops, r.reorientations), (1, 1), "seed {seed}: {r:?}");
            assert!(r.recover_s.is_some_and(|t| t < 3.0), "seed {seed}: {r:?}");
            assert!(c.steer_rad()[0] > 1.0, "{:?}", c.steer_rad());
        }
    }

    #[test]
    fn a_reorientation_commits_a_wheel_near_its_limit_to_the_branch_clear_of_it() {
        let mut c = controller(SteeringConfig::default());
        run(&mut c, about([0.0, 0.10], 0.3), 400);
        // The front-left line at 78°: its nearest angle is −102°, 3° from the limit. Driving
        // on, the wheel goes there; but when the wheels stop anyway (here: the command
        // jumps so that the rear-left wheel needs a 180° turn)...
        let r = c.geometry().wheels()[0].steer_axis_in_base_m;
        let line = 78f64.to_radians();
        let icr = [r.x - 0.3 * line.sin(), r.y + 0.3 * line.cos()];
        let cmd = about(icr, 0.3);
        assert!((exact(&c, &cmd)[0].steer_rad.to_degrees() + 102.0).abs() < 1e-6);
        let outs = run(&mut c, cmd, 400);
        assert_eq!((c.reorientation_stops(), c.reorientations()), (1, 1));
        // ...the front-left wheel takes +78° instead, 27° inside its range.
        assert!((c.steer_rad()[0].to_degrees() - 78.0).abs() < 1e-6);
        assert_eq!(outs.last().map(|o| o.state), Some(SteeringState::Driving));
        assert_at_exact_solution(&c, &cmd);
    }

    /// A translation at 0.3 m/s along `deg`.
    fn along_deg(deg: f64) -> Twist2 {
        let d = deg.to_radians();
        Twist2::new(0.3 * d.cos(), 0.3 * d.sin(), 0.0)
    }

    #[test]
    fn a_counted_stop_is_abandoned_only_well_within_the_threshold() {
        use SteeringState::*;
        let threshold_deg = SteeringConfig::default()
            .reorientation_threshold_rad
            .to_degrees();
        let resume_deg = threshold_deg
            - SteeringConfig::default()
                .reorientation_hysteresis_rad
                .to_degrees();
        // Driving along 30°, then along −70°: 100° of travel (110° is out of range), a stop.
        // Then, still decelerating, along −57° (87°: within the threshold, not within
        // 90° − 15°) or −40° (70°); both lines are far inside the range.
        for (back_deg, abandoned) in [(-57.0, false), (-40.0, true)] {
            let travel = 30.0 - back_deg;
            assert_eq!(travel <= resume_deg, abandoned);
            assert!(travel < threshold_deg);
            let mut c = controller(SteeringConfig::default());
            run(&mut c, along_deg(30.0), 300);
            assert_at_exact_solution(&c, &along_deg(30.0));
            let outs = run(&mut c, along_deg(-70.0), 3);
            assert!(outs.iter().all(|o| o.state == Decelerating), "{outs:?}");
            assert_eq!(c.reorientation_stops(), 1);
            let outs = run(&mut c, along_deg(back_deg), 400);
            let mut phases: Vec<SteeringState> = outs.iter().map(|o| o.state).collect();
            phases.dedup();
            if abandoned {
                assert_eq!(phases, vec![Driving], "{back_deg}°");
                assert_eq!(c.reorientations(), 0);
            } else {
                // Carried out: the wheels stop, reorient at standstill, drive on.
                assert_eq!(
                    phases,
                    vec![Decelerating, Reorienting, Driving],
                    "{back_deg}°"
                );
                assert_eq!(c.reorientations(), 1);
            }
            assert_eq!(c.reorientation_stops(), 1, "{back_deg}°");
            assert_at_exact_solution(&c, &along_deg(back_deg));
        }
    }

    #[test]
    fn a_continuation_beyond_the_threshold_gives_way_to_an_angle_within_it() {
        let mut c = controller(SteeringConfig::default());
        run(&mut c, along_deg(0.0), 300);
        // One step along 89°: within the threshold, the wheels start steering to +89°.
        run(&mut c, along_deg(89.0), 1);
        assert!(c.steer_rad().iter().all(|s| *s > 0.0));
        // Now along 92°: the continuation +92° is 91.1° away, the other angle −88° 88.9°.
        // The branch hysteresis alone would keep +92° (within 10° of −88°) and stop; the
        // wheels take −88° and steer on instead.
        let cmd = along_deg(92.0);
        let s = c.steer_rad()[0];
        let prev = [89f64.to_radians(); 4];
        let kept = wheel_targets(
            c.geometry(),
            &cmd,
            c.steer_rad(),
            &prev,
            c.config().branch_policy,
        );
        assert!((kept[0].steer_rad.to_degrees() - 92.0).abs() < 1e-9);
        assert!(kept[0].steer_rad - s > c.config().reorientation_threshold_rad);
        let outs = run(&mut c, cmd, 400);
        assert!(outs.iter().all(|o| o.state == SteeringState::Driving));
        assert_eq!((c.reorientation_stops(), c.reorientations()), (0, 0));
        assert!(
            c.steer_rad()
                .iter()
                .all(|s| (s.to_degrees() + 88.0).abs() < 1e-9)
        );
        assert_at_exact_solution(&c, &cmd);
    }

    #[test]
    fn the_threshold_hysteresis_is_validated() {
        let g = SteeringGeometry::from_description(&RobotDescription::irl1().base).unwrap();
        let t = SteeringConfig::default().reorientation_threshold_rad;
        for (h, ok) in [
            (0.0, true),
            (0.5 * t, true),
            (t, false),
            (-0.1, false),
            (f64::NAN, false),
        ] {
            let cfg = SteeringConfig {
                reorientation_hysteresis_rad: h,
                ..SteeringConfig::default()
            };
            assert_eq!(SteeringController::new(g.clone(), cfg).is_ok(), ok, "{h}");
        }
        // The threshold cannot be set at or below the hysteresis either.
        let mut c = controller(SteeringConfig::default());
        let cfg = SteeringConfig {
            reorientation_threshold_rad: SteeringConfig::default().reorientation_hysteresis_rad,
            ..SteeringConfig::default()
        };
        assert!(c.set_config(cfg).is_err());
    }

    /// A nominal command: rotation about an ICR, or translation along a direction.
    #[derive(Debug, Clone, Copy)]
    enum Nominal {
        About {
            icr: [f64; 2],
            yaw_radps: f64,
        },
        Along {
            dir_rad: f64,
            speed_mps: f64,
        },
        /// Resolved when the segment starts ([`resolve`]): wheel `wheel`'s rolling line at
        /// its heading then + 90° + `offset_rad`, i.e. right at the reorientation threshold,
        /// by a translation at `speed_mps` or, with `about = Some((rho_m, yaw_radps))`, a
        /// rotation about an ICR `rho_m` from that wheel's axis.
        Across {
            wheel: usize,
            offset_rad: f64,
            speed_mps: f64,
            about: Option<(f64, f64)>,
        },
    }

    /// Distance from `icr` to the nearest steering axis.
    fn icr_clearance_m(c: &SteeringController, icr: [f64; 2]) -> f64 {
        c.geometry()
            .wheels()
            .iter()
            .map(|w| (w.steer_axis_in_base_m - Vector2::new(icr[0], icr[1])).norm())
            .fold(f64::INFINITY, f64::min)
    }

    /// [`Nominal::Across`] made concrete from the controller's headings (a rotation whose ICR
    /// would come within 0.3 m of a steering axis becomes the translation along the same
    /// line); the others as they are.
    fn resolve(n: Nominal, c: &SteeringController) -> Nominal {
        let Nominal::Across {
            wheel,
            offset_rad,
            speed_mps,
            about,
        } = n
        else {
            return n;
        };
        let line = c.steer_rad()[wheel] + FRAC_PI_2 + offset_rad;
        if let Some((rho, w)) = about {
            let a = c.geometry().wheels()[wheel].steer_axis_in_base_m;
            let k = rho * w.signum();
            let icr = [a.x - k * line.sin(), a.y + k * line.cos()];
            if icr_clearance_m(c, icr) >= 0.3 {
                return Nominal::About { icr, yaw_radps: w };
            }
        }
        Nominal::Along {
            dir_rad: line,
            speed_mps,
        }
    }

    /// Lines near the ends of the range overlap (±75°, ±105°), where branches appear and
    /// vanish, or anywhere.
    fn edge_line() -> impl Strategy<Value = f64> {
        let edge = prop_oneof![Just(75.0), Just(-75.0), Just(105.0), Just(-105.0)];
        prop_oneof![
            3 => (edge, -4.0..4.0f64).prop_map(|(e, o)| (e + o).to_radians()),
            1 => -std::f64::consts::PI..std::f64::consts::PI,
        ]
    }

    fn nominal() -> impl Strategy<Value = Nominal> {
        let axes = RobotDescription::irl1()
            .base
            .wheels
            .iter()
            .map(|w| w.steer_axis_xy_m)
            .collect::<Vec<_>>();
        let yaw = (0.15..0.5f64, any::<bool>()).prop_map(|(w, neg)| if neg { -w } else { w });
        let far = move |icr: &[f64; 2]| {
            axes.iter()
                .all(|a| (a[0] - icr[0]).hypot(a[1] - icr[1]) >= 0.3)
        };
        // ICR placing wheel `i`'s rolling line at `line`, `rho` from its axis.
        let edge_icr =
            (0usize..4, edge_line(), 0.3..2.0f64, yaw.clone()).prop_map(|(i, line, rho, w)| {
                let a = RobotDescription::irl1().base.wheels[i].steer_axis_xy_m;
                let k = rho * w.signum();
                Nominal::About {
                    icr: [a[0] - k * line.sin(), a[1] + k * line.cos()],
                    yaw_radps: w,
                }
            });
        let any_icr = (prop::array::uniform2(-3.0..3.0f64), yaw)
            .prop_map(|(icr, w)| Nominal::About { icr, yaw_radps: w });
        let rotation = prop_oneof![3 => edge_icr, 1 => any_icr].prop_filter(
            "ICR at least 0.3 m from every steering axis",
            move |n| match n {
                Nominal::About { icr, .. } => far(icr),
                Nominal::Along { .. } | Nominal::Across { .. } => true,
            },
        );
        let translation = (edge_line(), 0.1..0.4f64)
            .prop_map(|(dir_rad, speed_mps)| Nominal::Along { dir_rad, speed_mps });
        prop_oneof![3 => rotation, 1 => translation]
    }

    /// How the commands of [`check_jittery`] are jittered around the nominal one.
    #[derive(Debug, Clone, Copy)]
    enum Jitter {
        /// The ICR moved up to 7 mm in each axis (each wheel's line by < 2°), the direction
        /// by up to 2°, the speeds by up to 10 % (the draws the CI case was found with).
        Legacy,
        /// Every wheel's rolling line moved by at most `amp_rad` either way: the direction of
        /// a translation by up to `amp_rad`, the ICR of a rotation anywhere within
        /// `ρ sin(amp_rad)` of its nominal place (ρ: its distance to the nearest steering
        /// axis); the speeds by up to 10 %. `extreme`: the translation's direction always
        /// at ±`amp_rad`, the ICR always on that circle, so the lines swing from one end of
        /// the band to the other far more often than with uniform draws.
        Lines { amp_rad: f64, extreme: bool },
    }

    /// The (resolved) nominal command with seeded jitter (see [`Jitter`]).
    fn jittered(
        c: &SteeringController,
        n: Nominal,
        jitter: Jitter,
        rng: &mut rand_chacha::ChaCha8Rng,
    ) -> Twist2 {
        use rand::Rng;
        let gain = rng.random_range(0.9..1.1);
        match (n, jitter) {
            (Nominal::About { icr, yaw_radps }, Jitter::Legacy) => {
                let dx = rng.random_range(-0.007..0.007);
                let dy = rng.random_range(-0.007..0.007);
                about([icr[0] + dx, icr[1] + dy], yaw_radps * gain)
            }
            (Nominal::Along { dir_rad, speed_mps }, Jitter::Legacy) => {
                let d = dir_rad + rng.random_range(-2.0..2.0f64).to_radians();
                Twist2::new(speed_mps * gain * d.cos(), speed_mps * gain * d.sin(), 0.0)
            }
            (Nominal::About { icr, yaw_radps }, Jitter::Lines { amp_rad, extreme }) => {
                let r_max = icr_clearance_m(c, icr) * amp_rad.sin();
                let r = if extreme {
                    r_max
                } else {
                    r_max * rng.random_range(0.0..=1.0f64).sqrt()
                };
                let phi = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
                about(
                    [icr[0] + r * phi.cos(), icr[1] + r * phi.sin()],
                    yaw_radps * gain,
                )
            }
            (Nominal::Along { dir_rad, speed_mps }, Jitter::Lines { amp_rad, extreme }) => {
                let e = if extreme {
                    if rng.random_bool(0.5) {
                        amp_rad
                    } else {
                        -amp_rad
                    }
                } else {
                    rng.random_range(-amp_rad..=amp_rad)
                };
                let d = dir_rad + e;
                Twist2::new(speed_mps * gain * d.cos(), speed_mps * gain * d.sin(), 0.0)
            }
            (Nominal::Across { .. }, _) => unreachable!("resolved at the segment start"),
        }
    }

    /// The body of [`jittery_commands_never_hold_the_wheels_in_reorienting`], shared with
    /// [`jitter_around_the_threshold_costs_one_stop_per_segment_at_most`] and the regression
    /// test of the case CI found. Per segment: no stretch in Reorienting longer than a
    /// reorientation may take, Driving (and moving) at its end, at most one reorientation
    /// stop, and every stop counted carried out (a reorientation follows it).
    fn check_jittery(
        start: [f64; 4],
        segments: &[Nominal],
        seed: u64,
        jitter: Jitter,
    ) -> Result<(), TestCaseError> {
        use rand::SeedableRng;
        let g = SteeringGeometry::from_description(&RobotDescription::irl1().base).unwrap();
        let mut c = SteeringController::with_headings(g, SteeringConfig::default(), start).unwrap();
        let bound = reorientation_bound_s(&c);
        // A stop needs at most this long to ramp the speeds to zero.
        let decel_bound = c
            .geometry()
            .wheels()
            .iter()
            .map(|w| w.max_drive_speed_mps / w.max_drive_accel_mps2)
            .fold(0.0, f64::max)
            + 5.0 * DT;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let mut streak = 0usize;
        // Steps since the controller last was Driving.
        let mut not_driving = 0usize;
        for (k, n) in segments.iter().enumerate() {
            let n = &resolve(*n, &c);
            let (stops0, reorientations0) = (c.reorientation_stops(), c.reorientations());
            // Driving on near a range limit is allowed, and the first jitter sample that
            // pushes the line out of range costs one stop (see the module docs): that may
            // come in the segment's last seconds, too late to finish within it. The stop
            // must then still complete, with the same command, within one deceleration
            // plus one reorientation of the moment the controller left Driving.
            for i in 0usize.. {
                let settled = c.state() == SteeringState::Driving
                    || not_driving as f64 * DT > decel_bound + bound;
                if i >= 500 && settled {
                    break;
                }
                let cmd = jittered(&c, *n, jitter, &mut rng);
                let out = c.step(&cmd, DT);
                streak = if out.state == SteeringState::Reorienting {
                    streak + 1
                } else {
                    0
                };
                not_driving = if out.state == SteeringState::Driving {
                    0
                } else {
                    not_driving + 1
                };
                prop_assert!(
                    streak as f64 * DT <= bound,
                    "segment {k} {n:?}: {streak} steps in Reorienting, headings {:?}",
                    c.steer_rad()
                );
            }
            prop_assert_eq!(
                c.state(),
                SteeringState::Driving,
                "segment {} {:?}: not Driving for {} steps",
                k,
                n,
                not_driving
            );
            prop_assert!(
                c.drive_mps().iter().any(|u| u.abs() > 1e-3),
                "segment {k} {n:?}: Driving at {:?} m/s",
                c.drive_mps()
            );
            let most = k as u64 + 1;
            prop_assert!(
                c.reorientation_stops() <= most && c.reorientations() <= most,
                "segment {k}: {} stops, {} reorientations",
                c.reorientation_stops(),
                c.reorientations()
            );
            let stops = c.reorientation_stops() - stops0;
            let reorientations = c.reorientations() - reorientations0;
            prop_assert!(
                stops <= 1 && stops <= reorientations,
                "segment {k} {n:?}: {stops} stops, {reorientations} reorientations"
            );
        }
        Ok(())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Whatever the headings and however a jittery command sits at the range edges, a
        /// reorientation ends within `(π + edge margin) / max_steer_rate` and costs at most
        /// one stop per change of nominal command.
        #[test]
        fn jittery_commands_never_hold_the_wheels_in_reorienting(
            start in prop::array::uniform4(-1.8326..=1.8326f64),
            segments in prop::collection::vec(nominal(), 1..4),
            seed in any::<u64>(),
        ) {
            check_jittery(start, &segments, seed, Jitter::Legacy)?;
        }
    }

    /// Segments that put some wheel's line right at the reorientation threshold from its
    /// heading (± 8°), by a translation or a rotation.
    fn across() -> impl Strategy<Value = Nominal> {
        let yaw = (0.15..0.5f64, any::<bool>()).prop_map(|(w, neg)| if neg { -w } else { w });
        (
            0usize..4,
            -8.0..8.0f64,
            0.1..0.4f64,
            prop::option::of((0.3..2.0f64, yaw)),
        )
            .prop_map(|(wheel, o, speed_mps, about)| Nominal::Across {
                wheel,
                offset_rad: o.to_radians(),
                speed_mps,
                about,
            })
    }

    /// Two translations: the first leaves the wheels about 90° (± 6°) from a line at a
    /// range edge (±75°, ±105°, ± 4°), the second drives along that line: the threshold and
    /// the range edge at once (the case CI found: −164° then −76°).
    fn edge_pair() -> impl Strategy<Value = Vec<Nominal>> {
        let edge = prop_oneof![Just(75.0), Just(-75.0), Just(105.0), Just(-105.0)];
        (edge, -6.0..6.0f64, -4.0..4.0f64, 0.1..0.4f64, 0.1..0.4f64).prop_map(
            |(e, o1, o2, v1, v2): (f64, f64, f64, f64, f64)| {
                vec![
                    Nominal::Along {
                        dir_rad: (e - 90.0 + o1).to_radians(),
                        speed_mps: v1,
                    },
                    Nominal::Along {
                        dir_rad: (e + o2).to_radians(),
                        speed_mps: v2,
                    },
                ]
            },
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(512))]
        /// Issue 11, point 4: under any command jitter of up to ±5° of every rolling line
        /// (uniform, or always at the full amplitude), a segment costs at most one
        /// reorientation stop, which is carried out (never counted, abandoned and counted
        /// again), from any headings, with segments anywhere, at the range edges, right at
        /// the reorientation threshold from the wheels, or both.
        #[test]
        fn jitter_around_the_threshold_costs_one_stop_per_segment_at_most(
            start in prop::array::uniform4(-1.8326..=1.8326f64),
            segments in prop::collection::vec(
                prop_oneof![
                    2 => nominal().prop_map(|n| vec![n]),
                    2 => across().prop_map(|n| vec![n]),
                    1 => edge_pair(),
                ],
                1..4,
            ).prop_map(|v| v.concat()),
            amp_deg in prop_oneof![Just(5.0), 0.5..5.0f64],
            extreme in any::<bool>(),
            seed in any::<u64>(),
        ) {
            let jitter = Jitter::Lines { amp_rad: amp_deg.to_radians(), extreme };
            check_jittery(start, &segments, seed, jitter)?;
        }
    }

    /// A case the property test found in CI (session 2): driving along −164° then along
    /// −76° (near the wheels' range overlap) with ±2° jitter cost 3 reorientation stops and
    /// no reorientation in the second segment. The wheels sat at ~15°, the line's two angles,
    /// −7x° and 10x°, both about 90° away, the 10x° one appearing and vanishing with the
    /// jitter at the +105° limit: a sample whose target was 91.6° away counted a stop, the
    /// next one's 88.3° abandoned it, three times in 0.1 s. Fixed by rules 3 (threshold
    /// hysteresis) and 4 of the module docs: one stop, carried out.
    #[test]
    fn regression_range_edge_jitter_costs_one_stop_at_most() {
        let segments = [
            Nominal::Along {
                dir_rad: -2.8694025431524524,
                speed_mps: 0.22668310099442077,
            },
            Nominal::Along {
                dir_rad: -1.3262233804624781,
                speed_mps: 0.1,
            },
        ];
        check_jittery([0.0; 4], &segments, 11530871345720142518, Jitter::Legacy).unwrap();
    }

    fn wild() -> impl Strategy<Value = f64> {
        prop_oneof![
            6 => -0.6..0.6f64,
            1 => prop::num::f64::ANY,
            1 => prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY), Just(0.0)],
        ]
    }

    fn wild_dt() -> impl Strategy<Value = f64> {
        prop_oneof![8 => 0.001..0.05f64, 1 => wild()]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(128))]
        #[test]
        fn outputs_are_finite_and_within_limits_for_any_input(
            steps in prop::collection::vec(((wild(), wild(), wild()), wild_dt(), 1usize..30), 1..12),
            estop_at in prop::option::of(0usize..12),
            compensate in any::<bool>(),
        ) {
            let cfg = SteeringConfig {
                compensate_steer_rate: compensate,
                ..SteeringConfig::default()
            };
            let mut c = controller(cfg);
            let wheels = c.geometry().wheels().clone();
            for (k, ((x, y, w), dt, n)) in steps.into_iter().enumerate() {
                if estop_at == Some(k) {
                    c.estop();
                }
                for _ in 0..n {
                    let prev = (*c.steer_rad(), *c.drive_mps());
                    let out = c.step(&Twist2::new(x, y, w), dt);
                    let dt_used = if dt.is_finite() && dt > 0.0 { dt } else { 0.0 };
                    for (i, (wg, s)) in wheels.iter().zip(out.wheels).enumerate() {
                        prop_assert!(s.steer_rad.is_finite() && s.drive_mps.is_finite());
                        prop_assert!(s.steer_rate_radps.is_finite());
                        prop_assert!(wg.in_range(s.steer_rad));
                        prop_assert!(s.drive_mps.abs() <= wg.max_drive_speed_mps);
                        prop_assert!(s.steer_rate_radps.abs() <= wg.max_steer_rate_radps);
                        prop_assert!((s.steer_rad - prev.0[i]).abs() <= wg.max_steer_rate_radps * dt_used * (1.0 + 1e-12) + 1e-12);
                        let u = c.drive_mps()[i];
                        if out.state != SteeringState::EStopped {
                            prop_assert!((u - prev.1[i]).abs() <= wg.max_drive_accel_mps2 * dt_used * (1.0 + 1e-12) + 1e-12);
                        } else {
                            prop_assert!(s.drive_mps == 0.0);
                        }
                    }
                }
            }
        }
    }
}

//! The paper's comparison condition: an operator driving the robot with a Logitech F710.

use handguide_control::steering::Pose2;
use nalgebra::Point2;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use handguide_cores::teleop::AxisMap;
pub use handguide_cores::teleop::f710::{F710_DEAD_ZONE, GamepadState, f710_axis, f710_twist};
use handguide_cores::teleop::input::{EV_ABS, EV_KEY, EV_SYN, SYN_REPORT};
use handguide_protocol::msg::InputEvent;

use super::path::PathTrack;
use super::{PeopleError, finite_in};

/// The simulated gamepad as a device: a Logitech F710 in XInput mode (the teleop node's
/// default [`AxisMap`]) whose sticks and enable button are where the operator puts them.
/// Like the kernel's evdev driver it reports only the values that changed, each report
/// closed by `SYN_REPORT`; nothing changed, nothing sent.
#[derive(Debug, Clone, Default)]
pub struct SimulatedF710 {
    map: AxisMap,
    last: Option<([i32; 3], bool)>,
}

impl SimulatedF710 {
    /// The events that take the device from its last reported state to `state`.
    pub fn events(&mut self, state: &GamepadState) -> Vec<InputEvent> {
        let m = self.map;
        let y = |v: f64| if m.invert_y { -v } else { v };
        let raw = [
            m.raw(state.axes[GamepadState::LEFT_X]),
            m.raw(state.axes[GamepadState::RIGHT_X]),
            m.raw(y(state.axes[GamepadState::RIGHT_Y])),
        ];
        let codes = [m.left_x, m.right_x, m.right_y];
        let mut out = Vec::new();
        for k in 0..3 {
            if self.last.is_none_or(|(r, _)| r[k] != raw[k]) {
                out.push(InputEvent {
                    kind: EV_ABS,
                    code: codes[k],
                    value: raw[k],
                });
            }
        }
        if self.last.is_none_or(|(_, e)| e != state.enable) {
            out.push(InputEvent {
                kind: EV_KEY,
                code: m.enable_button,
                value: i32::from(state.enable),
            });
        }
        if !out.is_empty() {
            out.push(InputEvent {
                kind: EV_SYN,
                code: SYN_REPORT,
                value: 0,
            });
        }
        self.last = Some((raw, state.enable));
        out
    }
}

/// How one gamepad operator drives.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GamepadParams {
    /// Pure-pursuit look-ahead along the path.
    pub lookahead_m: f64,
    /// Forward stick deflection on the straights.
    pub cruise_stick: f64,
    /// Yaw stick deflection when turning on the spot.
    pub turn_stick: f64,
    /// Bearing error to the look-ahead point above which the operator stops and turns on
    /// the spot.
    pub stop_turn_rad: f64,
    /// Bearing error below which they drive on again.
    pub resume_rad: f64,
    /// Yaw stick per unit of pure-pursuit curvature times forward stick; the paper's limit
    /// ratio `0.45 / 0.50` makes it exact pure pursuit.
    pub yaw_gain_m: f64,
    /// Largest yaw stick deflection while driving forward: the paper's participants rarely
    /// combined linear and angular motion, so sharper turns become stop-and-turn.
    pub max_drive_yaw_stick: f64,
    /// Lateral stick per metre of cross-track error while driving.
    pub lateral_gain_per_m: f64,
    /// Largest lateral stick deflection used.
    pub max_lateral_stick: f64,
    /// Forward stick is scaled by `1 − e / off_path_slow_m` (at least 0.3) at a distance `e`
    /// from the path.
    pub off_path_slow_m: f64,
    /// Uniform noise on a deflected axis (resampled at 10 Hz, seeded).
    pub stick_noise: f64,
    /// Uniform drift of a released axis around centre (inside the dead zone by default).
    pub rest_drift: f64,
    /// Remaining distance over which the operator slows down before the end.
    pub slow_down_m: f64,
    /// Done once the robot's centre is within this of the end.
    pub finish_radius_m: f64,
}

impl Default for GamepadParams {
    fn default() -> Self {
        GamepadParams {
            lookahead_m: 0.6,
            cruise_stick: 0.9,
            turn_stick: 0.8,
            stop_turn_rad: 0.6,
            resume_rad: 0.08,
            yaw_gain_m: 0.9,
            max_drive_yaw_stick: 0.35,
            lateral_gain_per_m: 3.0,
            max_lateral_stick: 0.4,
            off_path_slow_m: 0.3,
            stick_noise: 0.03,
            rest_drift: 0.04,
            slow_down_m: 0.6,
            finish_radius_m: 0.15,
        }
    }
}

impl GamepadParams {
    /// One simulated operator: look-ahead 0.45–0.75 m, cruise stick 0.75–1.0, turn stick
    /// 0.6–1.0, stop-and-turn threshold 0.4–0.65 rad, yaw stick while driving 0.3–0.5,
    /// around the defaults.
    pub fn sample(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let d = GamepadParams::default();
        GamepadParams {
            lookahead_m: rng.random_range(0.45..=0.75),
            cruise_stick: rng.random_range(0.75..=1.0),
            turn_stick: rng.random_range(0.6..=1.0),
            stop_turn_rad: rng.random_range(0.4..=0.65),
            max_drive_yaw_stick: rng.random_range(0.3..=0.5),
            ..d
        }
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), PeopleError> {
        finite_in("lookahead_m", self.lookahead_m, 0.05, 5.0)?;
        finite_in("cruise_stick", self.cruise_stick, 0.1, 1.0)?;
        finite_in("turn_stick", self.turn_stick, 0.1, 1.0)?;
        finite_in("stop_turn_rad", self.stop_turn_rad, 0.01, 3.0)?;
        finite_in("resume_rad", self.resume_rad, 0.001, self.stop_turn_rad)?;
        finite_in("yaw_gain_m", self.yaw_gain_m, 0.0, 10.0)?;
        finite_in("max_drive_yaw_stick", self.max_drive_yaw_stick, 0.0, 1.0)?;
        finite_in("lateral_gain_per_m", self.lateral_gain_per_m, 0.0, 100.0)?;
        finite_in("max_lateral_stick", self.max_lateral_stick, 0.0, 1.0)?;
        finite_in("off_path_slow_m", self.off_path_slow_m, 0.01, 10.0)?;
        finite_in("stick_noise", self.stick_noise, 0.0, 0.5)?;
        finite_in("rest_drift", self.rest_drift, 0.0, 0.5)?;
        finite_in("slow_down_m", self.slow_down_m, 0.01, 10.0)?;
        finite_in("finish_radius_m", self.finish_radius_m, 0.01, 5.0)?;
        Ok(())
    }
}

/// What the operator is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OperatorMode {
    /// Driving forward, steering gently towards the look-ahead point.
    Driving,
    /// Stopped, turning on the spot towards the look-ahead point.
    Turning,
    /// At the end: sticks and enable released.
    Done,
}

/// How far back and ahead of its last projection the robot is looked for on the path.
const PROJECTION_WINDOW_M: (f64, f64) = (0.3, 0.8);
/// Noise resampling period.
const NOISE_PERIOD_S: f64 = 0.1;

/// An operator driving the robot along a path with the gamepad, the way the paper's
/// participants did (section V): forward, stop, turn on the spot, forward again.
///
/// Each step the robot is projected on the path near its last projection; the bearing `α`
/// to the point `lookahead_m` further along decides: above `stop_turn_rad` the operator
/// lets go of the right stick and turns on the spot with the left one until `|α|` is below
/// `resume_rad`; otherwise they push forward (slowing over the last `slow_down_m`), with
/// the pure-pursuit yaw `yaw_gain · fwd · 2 sin α / L` and a small lateral correction
/// towards the path, the yaw stick capped at `max_drive_yaw_stick` (so a turn sharper than
/// that drifts the bearing past `stop_turn_rad`: stop, turn, go). The enable button is held
/// until the end.
#[derive(Debug, Clone)]
pub struct GamepadOperator {
    params: GamepadParams,
    path: PathTrack,
    rng: ChaCha8Rng,
    mode: OperatorMode,
    started: bool,
    s_robot_m: f64,
    noise: [f64; 4],
    next_noise_t_s: f64,
    turns_on_spot: u32,
    rejected_inputs: u64,
}

impl GamepadOperator {
    /// An operator about to drive along `path`.
    pub fn new(
        params: GamepadParams,
        path: Vec<Point2<f64>>,
        seed: u64,
    ) -> Result<Self, PeopleError> {
        params.validate()?;
        Ok(GamepadOperator {
            params,
            path: PathTrack::new(path)?,
            rng: ChaCha8Rng::seed_from_u64(seed),
            mode: OperatorMode::Driving,
            started: false,
            s_robot_m: 0.0,
            noise: [0.0; 4],
            next_noise_t_s: f64::NEG_INFINITY,
            turns_on_spot: 0,
            rejected_inputs: 0,
        })
    }

    /// The gamepad at time `t_s` given where the robot is. A non-finite input releases
    /// everything for that step (counted in [`GamepadOperator::rejected_inputs`]).
    ///
    /// The policy keeps no state but its mode and noise, so `_dt_s` is not needed; it is
    /// there for symmetry with the other people.
    pub fn step(&mut self, t_s: f64, _dt_s: f64, robot_pose: &Pose2) -> GamepadState {
        let finite = t_s.is_finite()
            && robot_pose.x_m.is_finite()
            && robot_pose.y_m.is_finite()
            && robot_pose.yaw_rad.is_finite();
        if !finite {
            self.rejected_inputs += 1;
            return GamepadState::RELEASED;
        }
        if self.mode == OperatorMode::Done {
            return GamepadState::RELEASED;
        }
        let p = self.params;
        let pos = robot_pose.position();
        let (lo, hi) = if self.started {
            (
                self.s_robot_m - PROJECTION_WINDOW_M.0,
                self.s_robot_m + PROJECTION_WINDOW_M.1,
            )
        } else {
            (0.0, PROJECTION_WINDOW_M.1)
        };
        self.started = true;
        self.s_robot_m = self.path.project_within(pos, lo, hi).0;
        let length = self.path.length_m();
        let remaining = length - self.s_robot_m;
        let to_end = (pos - self.path.end()).norm();
        if remaining <= p.lookahead_m && to_end <= p.finish_radius_m {
            self.mode = OperatorMode::Done;
            return GamepadState::RELEASED;
        }

        let target = robot_pose.body_from_world(self.path.point_at(self.s_robot_m + p.lookahead_m));
        let bearing = target.y.atan2(target.x);
        let distance = target.coords.norm().max(1e-3);
        match self.mode {
            OperatorMode::Driving if bearing.abs() > p.stop_turn_rad => {
                self.mode = OperatorMode::Turning;
                self.turns_on_spot += 1;
            }
            OperatorMode::Turning if bearing.abs() < p.resume_rad => {
                self.mode = OperatorMode::Driving;
            }
            _ => {}
        }
        let (forward, yaw, lateral) = match self.mode {
            OperatorMode::Turning => {
                let yaw = bearing.signum() * p.turn_stick * (bearing.abs() / 0.4).clamp(0.25, 1.0);
                (0.0, yaw, 0.0)
            }
            _ => {
                let left = if remaining <= p.lookahead_m {
                    to_end
                } else {
                    remaining
                };
                let nearest = robot_pose.body_from_world(self.path.point_at(self.s_robot_m));
                // Off the path, the operator slows down while correcting sideways.
                let off_path = (1.0 - nearest.coords.norm() / p.off_path_slow_m).clamp(0.3, 1.0);
                let forward = p.cruise_stick * (left / p.slow_down_m).clamp(0.2, 1.0) * off_path;
                let yaw = (p.yaw_gain_m * forward * 2.0 * bearing.sin() / distance)
                    .clamp(-p.max_drive_yaw_stick, p.max_drive_yaw_stick);
                let lateral = (p.lateral_gain_per_m * nearest.y)
                    .clamp(-p.max_lateral_stick, p.max_lateral_stick);
                (forward, yaw, lateral)
            }
        };
        let mut axes = [0.0; 4];
        axes[GamepadState::LEFT_X] = -yaw;
        axes[GamepadState::RIGHT_X] = -lateral;
        axes[GamepadState::RIGHT_Y] = forward;

        if t_s >= self.next_noise_t_s {
            self.next_noise_t_s = t_s + NOISE_PERIOD_S;
            for n in &mut self.noise {
                *n = self.rng.random_range(-1.0..=1.0);
            }
        }
        for (a, n) in axes.iter_mut().zip(self.noise) {
            let amplitude = if *a == 0.0 {
                p.rest_drift
            } else {
                p.stick_noise
            };
            *a = (*a + amplitude * n).clamp(-1.0, 1.0);
        }
        GamepadState { axes, enable: true }
    }

    /// The robot's centre is at the end of the path; the operator has let go.
    pub fn finished(&self) -> bool {
        self.mode == OperatorMode::Done
    }

    /// What the operator is doing.
    pub fn mode(&self) -> OperatorMode {
        self.mode
    }

    /// How far the robot's projection has come along the path, `0..=1`.
    pub fn progress(&self) -> f64 {
        self.s_robot_m / self.path.length_m()
    }

    /// How many times the operator stopped to turn on the spot.
    pub fn turns_on_spot(&self) -> u32 {
        self.turns_on_spot
    }

    /// Steps whose inputs were not finite.
    pub fn rejected_inputs(&self) -> u64 {
        self.rejected_inputs
    }

    /// The parameters.
    pub fn params(&self) -> &GamepadParams {
        &self.params
    }
}

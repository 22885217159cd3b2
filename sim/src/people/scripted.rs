//! Scripted forces: constant pushes and pulls on chosen arms for chosen durations, for
//! repeatable scenarios (step responses, a sideways pull in the door, one-arm guidance).

use handguide_control::steering::Pose2;
use handguide_protocol::robot::ArmSide;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::{PeopleError, invalid};

/// The frame a scripted force is given in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ForceFrame {
    /// The robot's base frame `{B}`: the force turns with the robot.
    #[default]
    Base,
    /// The world frame: the force keeps its direction while the robot turns.
    World,
}

/// One constant force on one gripper over `[start_s, end_s)`.
///
/// In a scenario file (TOML):
///
/// ```toml
/// [[forces]]
/// arm = "left"              # "left" or "right"
/// start_s = 1.0
/// end_s = 3.0               # > start_s
/// force_n = [20.0, 0.0, 0.0]
/// frame = "base"            # "base" (default) or "world"
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ForceSegment {
    /// Which gripper.
    pub arm: ArmSide,
    /// When the force starts (inclusive).
    pub start_s: f64,
    /// When it stops (exclusive).
    pub end_s: f64,
    /// The force, in `frame`.
    pub force_n: [f64; 3],
    /// The frame of `force_n`.
    #[serde(default)]
    pub frame: ForceFrame,
}

/// `[start_s, end_s)` must be a window from `0` on; errors name `{at}.start_s`/`{at}.end_s`.
fn check_window(at: &str, start_s: f64, end_s: f64) -> Result<(), PeopleError> {
    if !(start_s.is_finite() && start_s >= 0.0) {
        return Err(invalid(
            format!("{at}.start_s"),
            format!("must be finite and >= 0, is {start_s}"),
        ));
    }
    if !(end_s.is_finite() && end_s > start_s) {
        return Err(invalid(
            format!("{at}.end_s"),
            format!("must be finite and > start_s ({start_s}), is {end_s}"),
        ));
    }
    Ok(())
}

impl ForceSegment {
    /// Checks the segment; `at` prefixes the field names in errors (`[2]` gives `[2].end_s`).
    pub fn validate(&self, at: &str) -> Result<(), PeopleError> {
        check_window(at, self.start_s, self.end_s)?;
        for (i, f) in self.force_n.iter().enumerate() {
            if !f.is_finite() {
                return Err(invalid(
                    format!("{at}.force_n[{i}]"),
                    format!("must be finite, is {f}"),
                ));
            }
        }
        Ok(())
    }

    /// Whether the segment acts at `t_s`.
    pub fn active_at(&self, t_s: f64) -> bool {
        self.start_s <= t_s && t_s < self.end_s
    }
}

/// A person's grip on a gripper while a script pushes or pulls it: the hand holds the
/// gripper's height, a spring-damper along the vertical toward the height at which the hand
/// took the gripper (when a segment started acting on it). A bare scripted force leaves the gripper free to swing about the arm's
/// free shoulder tilt joint (zero stiffness): a pull along the arm is stable, but a push
/// buckles the arm onto its tilt stops, as pushing a hinged stick does. A hand does not let
/// that happen.
///
/// ```toml
/// [operator]
/// kind = "scripted"
/// grip = { stiffness_n_per_m = 300.0, damping_ns_per_m = 30.0 }
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grip {
    /// Vertical stiffness of the hand, N/m (≥ 0).
    pub stiffness_n_per_m: f64,
    /// Vertical damping of the hand, N·s/m (≥ 0).
    pub damping_ns_per_m: f64,
    /// Horizontal stiffness of the hand, N/m (≥ 0; absent: 0, the hand lets the gripper go
    /// where the arm takes it horizontally).
    #[serde(default)]
    pub planar_stiffness_n_per_m: f64,
    /// Horizontal damping of the hand on the gripper's motion relative to the robot, N·s/m
    /// (≥ 0; absent: 0).
    #[serde(default)]
    pub planar_damping_ns_per_m: f64,
}

impl Grip {
    /// Checks the gains; `at` prefixes the field names in errors.
    pub fn validate(&self, at: &str) -> Result<(), PeopleError> {
        for (name, v) in [
            ("stiffness_n_per_m", self.stiffness_n_per_m),
            ("damping_ns_per_m", self.damping_ns_per_m),
            ("planar_stiffness_n_per_m", self.planar_stiffness_n_per_m),
            ("planar_damping_ns_per_m", self.planar_damping_ns_per_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(invalid(
                    format!("{at}.{name}"),
                    format!("must be finite and >= 0, is {v}"),
                ));
            }
        }
        Ok(())
    }

    /// The force the hand adds, in `{B}`, with the gripper at `hand_b_m` moving at
    /// `vel_b_mps` relative to the robot, holding it at `held_b_m` (all in `{B}`): vertical
    /// and horizontal spring-dampers.
    pub fn force_base_n(
        &self,
        hand_b_m: &Vector3<f64>,
        held_b_m: &Vector3<f64>,
        vel_b_mps: &Vector3<f64>,
    ) -> Vector3<f64> {
        let e = hand_b_m - held_b_m;
        let (kp, cp) = (self.planar_stiffness_n_per_m, self.planar_damping_ns_per_m);
        Vector3::new(
            -kp * e.x - cp * vel_b_mps.x,
            -kp * e.y - cp * vel_b_mps.y,
            -self.stiffness_n_per_m * e.z - self.damping_ns_per_m * vel_b_mps.z,
        )
    }
}

/// The hand moving the point where it holds a gripper: by `delta_b_m` (in `{B}`, so it
/// turns with the robot) at a constant rate over `[start_s, end_s)`, needing a [`Grip`]
/// (whose springs pull the gripper after the point). An arm is held from its first move's
/// start to its last move's end, at the point where the hand took it plus the moves so far:
/// a person lifting an arm, pushing it round and holding it there, as the spin gesture
/// needs (a raised arm's shoulder tilt is free: under constant forces alone it flails).
///
/// ```toml
/// [[operator.moves]]
/// arm = "left"
/// start_s = 0.5
/// end_s = 2.5
/// delta_b_m = [-0.55, 0.0, 0.45]
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HandMove {
    /// Which gripper.
    pub arm: ArmSide,
    /// When the move starts.
    pub start_s: f64,
    /// When it ends (> `start_s`).
    pub end_s: f64,
    /// How far the hold point moves, in `{B}`.
    pub delta_b_m: [f64; 3],
}

impl HandMove {
    /// Checks the move; `at` prefixes the field names in errors.
    pub fn validate(&self, at: &str) -> Result<(), PeopleError> {
        check_window(at, self.start_s, self.end_s)?;
        for (k, v) in self.delta_b_m.iter().enumerate() {
            if !(v.is_finite() && v.abs() <= 2.0) {
                return Err(invalid(
                    format!("{at}.delta_b_m[{k}]"),
                    format!("must be finite and within ±2 m, is {v}"),
                ));
            }
        }
        Ok(())
    }

    /// How far this move has taken the hold point at `t_s`.
    pub fn offset_at(&self, t_s: f64) -> Vector3<f64> {
        let f = ((t_s - self.start_s) / (self.end_s - self.start_s)).clamp(0.0, 1.0);
        Vector3::from(self.delta_b_m) * f
    }

    /// Whether `moves` hold `arm` at `t_s` (from the first move's start to the last's end),
    /// and the hold point's offset from where the hand took the gripper.
    pub fn hold_at(moves: &[HandMove], arm: ArmSide, t_s: f64) -> Option<Vector3<f64>> {
        let mine = moves.iter().filter(|m| m.arm == arm);
        let (first, last) = mine
            .clone()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), m| {
                (a.min(m.start_s), b.max(m.end_s))
            });
        (first <= t_s && t_s < last).then(|| mine.map(|m| m.offset_at(t_s)).sum())
    }
}

/// A validated list of [`ForceSegment`]s. Deserialises from a list of segments (validating
/// it), so a scenario can hold one as `forces = [...]` or `[[forces]]` tables.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(try_from = "Vec<ForceSegment>", into = "Vec<ForceSegment>")]
pub struct ScriptedForces {
    segments: Vec<ForceSegment>,
}

impl TryFrom<Vec<ForceSegment>> for ScriptedForces {
    type Error = PeopleError;

    fn try_from(segments: Vec<ForceSegment>) -> Result<Self, Self::Error> {
        ScriptedForces::new(segments)
    }
}

impl From<ScriptedForces> for Vec<ForceSegment> {
    fn from(s: ScriptedForces) -> Self {
        s.segments
    }
}

impl ScriptedForces {
    /// Validates the segments (errors name `[i].field`).
    pub fn new(segments: Vec<ForceSegment>) -> Result<Self, PeopleError> {
        for (i, s) in segments.iter().enumerate() {
            s.validate(&format!("[{i}]"))?;
        }
        Ok(ScriptedForces { segments })
    }

    /// The segments.
    pub fn segments(&self) -> &[ForceSegment] {
        &self.segments
    }

    /// When the last segment ends (0 with none).
    pub fn end_s(&self) -> f64 {
        self.segments.iter().map(|s| s.end_s).fold(0.0, f64::max)
    }

    /// The force on each gripper (left, right) at `t_s`, in the world frame: the sum of the
    /// active segments on that arm (base-frame ones rotated by the robot's yaw), `None` when
    /// no segment acts on it.
    pub fn forces_at(&self, t_s: f64, robot_pose: &Pose2) -> [Option<Vector3<f64>>; 2] {
        let (s, c) = robot_pose.yaw_rad.sin_cos();
        let mut out = [None; 2];
        for seg in self.segments.iter().filter(|seg| seg.active_at(t_s)) {
            let [x, y, z] = seg.force_n;
            let f = match seg.frame {
                ForceFrame::World => Vector3::new(x, y, z),
                ForceFrame::Base => Vector3::new(c * x - s * y, s * x + c * y, z),
            };
            let slot = &mut out[match seg.arm {
                ArmSide::Left => 0,
                ArmSide::Right => 1,
            }];
            *slot = Some(slot.unwrap_or_else(Vector3::zeros) + f);
        }
        out
    }
}

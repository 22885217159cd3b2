//! What a run reports: [`RunSummary`] (the metrics, serialised as JSON by the CLIs and on
//! `<ns>/sim/summary`), why it ended, and the errors of setting one up. Computed by the
//! simulated hardware from the physics and from the typed messages the nodes publish, so
//! the in-process runner and the Zenoh lockstep report the same numbers by the same code.

use serde::Serialize;

use crate::world::Pose2;

/// Radius of the gripper disc used for the arm clearance.
pub const GRIPPER_RADIUS_M: f64 = 0.05;
/// Radius of the elbow and forearm discs used for the arm clearance.
pub const FOREARM_RADIUS_M: f64 = 0.04;
/// Width of a wheel's outline (its tyre; its length is the wheel's diameter), used for the
/// chassis clearance: a steered wheel reaches past the footprint rectangle.
pub const WHEEL_WIDTH_M: f64 = 0.06;

/// A runner that could not be built.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The scenario asks for something the built-in runner does not simulate.
    #[error(
        "scenario field `{field}` (kind = {kind:?}) is not supported by the built-in runner: {reason}"
    )]
    Unsupported {
        /// Dotted field, e.g. `faults[0]`.
        field: String,
        /// The fault or option kind.
        kind: &'static str,
        /// Why.
        reason: &'static str,
    },
    /// A component refused its configuration.
    #[error("cannot set up the {what}: {message}")]
    Setup {
        /// Which component (`left arm plant`, `guidance`, ...).
        what: String,
        /// Its error.
        message: String,
    },
}

/// A planar pose for reports.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseSummary {
    /// x in the world.
    pub x_m: f64,
    /// y in the world.
    pub y_m: f64,
    /// Heading.
    pub yaw_rad: f64,
}

impl From<Pose2> for PoseSummary {
    fn from(p: Pose2) -> Self {
        PoseSummary {
            x_m: p.x_m,
            y_m: p.y_m,
            yaw_rad: p.yaw_rad,
        }
    }
}

/// When the robot's centre first entered a region listed in the end conditions.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Visit {
    /// Region name.
    pub region: String,
    /// Simulated time of entry.
    pub t_s: f64,
}

/// Why a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EndReason {
    /// Every end condition held.
    Completed,
    /// `duration_s` ran out first.
    Timeout,
    /// The run was stopped from outside (Ctrl-C, SIGTERM) before it ended: the summary is
    /// partial.
    Interrupted,
}

/// The metrics of one run (serialised as JSON by the CLI).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSummary {
    /// Scenario name.
    pub scenario: String,
    /// Seed of the run.
    pub seed: u64,
    /// `guide`, `gamepad` or `scripted`.
    pub operator: String,
    /// The end conditions held before `duration_s` (always true for a time-only scenario).
    pub completed: bool,
    /// Why it ended.
    pub end_reason: EndReason,
    /// Simulated time at the end (the completion time when completed).
    pub duration_s: f64,
    /// Physics steps taken.
    pub sim_steps: u64,
    /// Times the wheels had to stop while moving to reorient (the base's count, from its
    /// `BaseState`).
    pub reorientation_stops: u64,
    /// Simulated time the base reported itself reorienting (each `BaseState` holds until the
    /// next).
    pub reorientation_time_s: f64,
    /// Onsets of contact between the robot (chassis or arms) and a wall.
    pub collisions: u64,
    /// Onsets of contact between the chassis alone (footprint and wheels) and a wall.
    pub footprint_collisions: u64,
    /// Simulated time spent in contact.
    pub time_in_collision_s: f64,
    /// Smallest clearance of the chassis: its footprint rectangle and each wheel's outline
    /// (diameter by [`WHEEL_WIDTH_M`], at its contact point and steering angle).
    pub min_clearance_m: f64,
    /// Smallest clearance counting the arms (elbows, forearms, grippers as discs).
    pub min_clearance_with_arms_m: f64,
    /// Largest force the operator applied at one gripper, N: the maximum over the physics
    /// steps of `F(t) = max(|f_left(t)|, |f_right(t)|)` (0 at a step where no gripper is
    /// held).
    pub peak_force_n: f64,
    /// Largest force magnitude the guide estimated at one gripper, N: its valid
    /// `ArmWrench` messages, each held until the next. In `paper` mode it reads an axial
    /// pull at a fraction of its size.
    pub peak_estimated_force_n: f64,
    /// Mean over the physics steps of the same `F(t)` as `peak_force_n` (so never above
    /// it), N: steps without any applied force count as 0.
    pub mean_force_n: f64,
    /// Largest force the operator applied at each gripper, `[left, right]`, N.
    pub peak_gripper_force_n: [f64; 2],
    /// Mean over the physics steps of the force applied at each gripper, `[left, right]`
    /// (0 while it is not held), N.
    pub mean_gripper_force_n: [f64; 2],
    /// Distance travelled by the base centre.
    pub path_length_m: f64,
    /// `path_length_m / duration_s`.
    pub mean_speed_mps: f64,
    /// Highest planar speed of the base.
    pub peak_speed_mps: f64,
    /// Yaw the base turned on the spot: `∫|ω| dt` over the steps its centre moved slower than
    /// [`crate::hardware::ON_SPOT_SPEED_MPS`], rad.
    pub on_spot_turn_rad: f64,
    /// Where the robot ended.
    pub final_pose: PoseSummary,
    /// `ArmWrench` messages the guide published flagged invalid (singular pose, a reading
    /// the estimator refused), both arms.
    pub estimator_invalid_count: u64,
    /// Velocity commands lost to a `command_loss` fault (in-process transport only).
    pub commands_lost: u64,
    /// RMS wheel slip of the base plant over the run.
    pub slip_rms_mps: f64,
    /// RMS jerk of the executed planar velocity of the base, sampled at 100 Hz
    /// ([`crate::smoothness`]): each reversal of the acceleration adds to it, so a limit
    /// cycle between person and robot reads high, m/s³.
    pub jerk_rms_mps3: f64,
    /// RMS jerk of the executed yaw rate, the same way, rad/s³.
    pub yaw_jerk_rms_radps3: f64,
    /// Regions of the end conditions, when first entered.
    pub visits: Vec<Visit>,
    /// Operator progress at the end (fraction of its path or script, 0..1).
    pub operator_progress: f64,
}

impl RunSummary {
    /// A few human-readable lines.
    pub fn to_text(&self) -> String {
        let status = match (self.completed, self.end_reason) {
            (true, _) => "completed",
            (false, EndReason::Interrupted) => "INTERRUPTED (partial summary)",
            (false, _) => "NOT completed (timeout)",
        };
        let visits: Vec<String> = self
            .visits
            .iter()
            .map(|v| format!("{} at {:.1} s", v.region, v.t_s))
            .collect();
        format!(
            "scenario {} (seed {}, {} operator): {status} in {:.2} s simulated ({} steps)\n\
             visits:               {}\n\
             reorientation stops:  {} ({:.2} s reorienting)\n\
             collisions:           {} (chassis {}), {:.3} s in contact\n\
             min clearance:        {:.3} m chassis, {:.3} m with arms\n\
             peak force:           {:.1} N applied, {:.1} N estimated (mean {:.1} N)\n\
             per gripper:          left {:.1} N peak, {:.1} N mean; right {:.1} N peak, {:.1} N mean\n\
             path length:          {:.2} m, mean speed {:.3} m/s, peak {:.3} m/s\n\
             turned on the spot:   {:.2} rad\n\
             final pose:           x {:.3} m, y {:.3} m, yaw {:.3} rad\n\
             estimator invalid:    {}   commands lost: {}   slip rms: {:.4} m/s\n\
             smoothness:           jerk rms {:.2} m/s^3, yaw {:.2} rad/s^3",
            self.scenario,
            self.seed,
            self.operator,
            self.duration_s,
            self.sim_steps,
            if visits.is_empty() {
                "-".to_string()
            } else {
                visits.join(", ")
            },
            self.reorientation_stops,
            self.reorientation_time_s,
            self.collisions,
            self.footprint_collisions,
            self.time_in_collision_s,
            self.min_clearance_m,
            self.min_clearance_with_arms_m,
            self.peak_force_n,
            self.peak_estimated_force_n,
            self.mean_force_n,
            self.peak_gripper_force_n[0],
            self.mean_gripper_force_n[0],
            self.peak_gripper_force_n[1],
            self.mean_gripper_force_n[1],
            self.path_length_m,
            self.mean_speed_mps,
            self.peak_speed_mps,
            self.on_spot_turn_rad,
            self.final_pose.x_m,
            self.final_pose.y_m,
            self.final_pose.yaw_rad,
            self.estimator_invalid_count,
            self.commands_lost,
            self.slip_rms_mps,
            self.jerk_rms_mps3,
            self.yaw_jerk_rms_radps3,
        )
    }
}

//! A person who guides the robot along a path by pulling on one or both grippers.

use std::collections::VecDeque;

use handguide_control::steering::Pose2;
use nalgebra::{Point2, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::path::{Hairpin, PathTrack};
use super::scripted::Grip;
use super::{PeopleError, finite_in, wrap_angle};

mod three_point;
use three_point::ThreePoint;

/// How the guide holds the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Hold {
    /// The left gripper only.
    Left,
    /// The right gripper only.
    Right,
    /// Both grippers.
    Both,
}

impl Hold {
    /// Whether the gripper `index` (0 left, 1 right) is held.
    pub fn holds(self, index: usize) -> bool {
        matches!(
            (self, index),
            (Hold::Left, 0) | (Hold::Right, 1) | (Hold::Both, 0 | 1)
        )
    }
}

/// How one guide behaves.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GuideParams {
    /// Speed at which the person walks along the path when not waiting (≤ 1 m/s).
    pub walking_speed_mps: f64,
    /// Largest force the person applies on one gripper.
    pub max_force_n: f64,
    /// Stiffness of the person's arm between hand target and gripper.
    pub spring_n_per_m: f64,
    /// Damping on the velocity difference between hand target and gripper.
    pub damping_ns_per_m: f64,
    /// Time between the person seeing the robot and their hands acting on it.
    pub reaction_delay_s: f64,
    /// The furthest ahead of the robot's projection on the path the person's lead frame (and
    /// with it their hands and body) goes: the person waits for the robot beyond that. Within
    /// it, the lead is whatever gives the pull the person wants (see [`Guide`]).
    pub lead_m: f64,
    /// The pull the person settles on while the robot keeps up: the component of the force
    /// along their heading, per held gripper.
    pub comfortable_pull_n: f64,
    /// The person pulls harder once the robot has advanced along the path slower than this
    /// fraction of their walking speed for `patience_s`, and eases back to the comfortable
    /// pull once it does not.
    pub sluggish_fraction: f64,
    /// How long the person lets the robot be sluggish before pulling harder.
    pub patience_s: f64,
    /// Time the person takes to go from the comfortable pull to `max_force_n` while the robot
    /// is sluggish (and back once it follows).
    pub effort_time_s: f64,
    /// Time constant with which the person corrects their lead towards the pull they want.
    pub pull_adjust_time_s: f64,
    /// The run is over once the person is at the end and the robot's centre within this.
    pub finish_radius_m: f64,
    /// Relative variation of the walking speed from one path segment to the next (seeded).
    pub speed_jitter: f64,
    /// Fastest the person turns their lead frame (and so their hands) to the path heading.
    pub turn_rate_radps: f64,
    /// The person keeps the robot (chassis and arms) this far from the walls: closer, they
    /// move both hands away from the nearest wall by half the shortfall, so the robot is
    /// pulled off it (0: they do not look).
    pub wall_margin_m: f64,
    /// Closer than this to a wall (a door, a corridor's corner), the person walks slower,
    /// down to `careful_speed_fraction` of their pace at contact, in proportion (0, the
    /// default: they do not slow; drawn per participant at 0.15–0.25 m, it put 2 of 20
    /// sampled participants into a mild yaw limit cycle in the doorway, docs/SCENARIOS.md
    /// "The study").
    pub careful_clearance_m: f64,
    /// The fraction of their pace the person walks at with the robot touching a wall.
    pub careful_speed_fraction: f64,
    /// Where the free width across their path (wall to wall, square to it) is narrower
    /// than this (a door, a gap between furniture), the person slows to
    /// `passage_speed_mps`: they see it coming, slow down over the [`PASSAGE_RAMP_M`] before
    /// it and pick up over as much after it, as planned from the path and the world,
    /// whatever the robot does (0, the default: they do not). Their pace follows the plan
    /// over 0.5 s, so they reach the passage a little faster than the cap (about 0.1 m/s
    /// with the defaults). Needs the world: see [`Guide::slow_at_passages`].
    pub passage_width_m: f64,
    /// The fastest the person walks through a passage (an absolute pace: slower than the
    /// robot's 0.45 m/s, or a person who slows down would still outpace it).
    pub passage_speed_mps: f64,
    /// Where the path doubles back (turns by more than this within 1.5 m), the person does
    /// not walk the robot round the turn but turns it on the spot with the spin gesture
    /// (see [`Guide`]); 0, the default: they never do (a person who was not shown the
    /// gesture, or a robot without it).
    pub spin_above_rad: f64,
    /// How far the person pushes the raised gripper sideways, round the pan axis, for the
    /// spin gesture.
    pub spin_push_m: f64,
    /// Where the path doubles back (turns by more than this within 1.5 m), the person does
    /// not walk the robot round the turn but turns it with a **three-point turn**: forward
    /// and turning until a wall is ahead, backward (turning on, holding both grippers)
    /// until a wall is behind or it has backed enough, and so on until the robot faces the
    /// way on (see [`Guide`]); 0, the default: they never do. A person chooses one
    /// manoeuvre: this and `spin_above_rad` cannot both be set.
    pub three_point_above_rad: f64,
}

impl Default for GuideParams {
    fn default() -> Self {
        GuideParams {
            walking_speed_mps: 0.7,
            max_force_n: 40.0,
            spring_n_per_m: 300.0,
            damping_ns_per_m: 30.0,
            reaction_delay_s: 0.2,
            lead_m: 0.25,
            comfortable_pull_n: 10.0,
            sluggish_fraction: 0.5,
            patience_s: 1.0,
            effort_time_s: 2.0,
            pull_adjust_time_s: 0.5,
            finish_radius_m: 0.3,
            speed_jitter: 0.15,
            turn_rate_radps: 1.2,
            wall_margin_m: 0.08,
            careful_clearance_m: 0.0,
            careful_speed_fraction: 0.6,
            passage_width_m: 0.0,
            passage_speed_mps: 0.3,
            spin_above_rad: 0.0,
            spin_push_m: 0.15,
            three_point_above_rad: 0.0,
        }
    }
}

impl GuideParams {
    /// Fastest walking speed accepted.
    pub const MAX_WALKING_SPEED_MPS: f64 = 1.0;

    /// `spin_above_rad` of a person who was shown the spin gesture: they use it where the
    /// path doubles back by more than 2.5 rad (143°) within 1.5 m (of the study's worlds,
    /// only the U-turn's end; the doorway's loop turns 1.9 rad in 1.5 m). An assumption.
    pub const SHOWN_SPIN_ABOVE_RAD: f64 = 2.5;

    /// `three_point_above_rad` of a person who turns the robot round with three-point turns:
    /// where the path turns by more than 1.65 rad (95°) within 1.5 m: of the study's worlds,
    /// the U-turn's end (π) and the loop in the room of the doorway and the doors (1.95 rad,
    /// the paper's Fig. 6(b) against the loop of 6(a)), not the L corridor's right angle
    /// (1.57 rad), which they walk. An assumption.
    pub const THREE_POINT_ABOVE_RAD: f64 = 1.65;

    /// One simulated participant: every behavioural parameter drawn uniformly around the
    /// default (walking speed 0.5–0.9 m/s, force limit 30–50 N, stiffness 200–400 N/m,
    /// damping 20–40 N·s/m, reaction delay 0.12–0.28 s, lead 0.17–0.33 m, comfortable pull
    /// 6–14 N, effort time 1–3 s, wall margin 0.05–0.11 m; no careful pace; slowing to
    /// 0.25–0.35 m/s through doors, [`SAMPLED_PASSAGE_WIDTH_M`]). Same seed, same
    /// participant.
    pub fn sample(seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let d = GuideParams::default();
        let mut around = |centre: f64, half: f64| rng.random_range(centre - half..=centre + half);
        GuideParams {
            walking_speed_mps: around(d.walking_speed_mps, 0.2),
            max_force_n: around(d.max_force_n, 10.0),
            spring_n_per_m: around(d.spring_n_per_m, 100.0),
            damping_ns_per_m: around(d.damping_ns_per_m, 10.0),
            reaction_delay_s: around(d.reaction_delay_s, 0.08),
            lead_m: around(d.lead_m, 0.08),
            comfortable_pull_n: around(d.comfortable_pull_n, 4.0),
            effort_time_s: around(d.effort_time_s, 1.0),
            wall_margin_m: around(d.wall_margin_m, 0.03),
            passage_width_m: SAMPLED_PASSAGE_WIDTH_M,
            passage_speed_mps: around(d.passage_speed_mps, 0.05),
            ..d
        }
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<(), PeopleError> {
        finite_in(
            "walking_speed_mps",
            self.walking_speed_mps,
            f64::MIN_POSITIVE,
            Self::MAX_WALKING_SPEED_MPS,
        )?;
        finite_in("max_force_n", self.max_force_n, f64::MIN_POSITIVE, 1000.0)?;
        finite_in(
            "spring_n_per_m",
            self.spring_n_per_m,
            f64::MIN_POSITIVE,
            1e5,
        )?;
        finite_in("damping_ns_per_m", self.damping_ns_per_m, 0.0, 1e4)?;
        finite_in("reaction_delay_s", self.reaction_delay_s, 0.0, 2.0)?;
        finite_in("lead_m", self.lead_m, f64::MIN_POSITIVE, 5.0)?;
        finite_in(
            "comfortable_pull_n",
            self.comfortable_pull_n,
            0.0,
            self.max_force_n,
        )?;
        finite_in("sluggish_fraction", self.sluggish_fraction, 0.0, 1.0)?;
        finite_in("patience_s", self.patience_s, 0.0, 60.0)?;
        finite_in("effort_time_s", self.effort_time_s, 0.01, 60.0)?;
        finite_in("pull_adjust_time_s", self.pull_adjust_time_s, 0.01, 10.0)?;
        finite_in(
            "finish_radius_m",
            self.finish_radius_m,
            f64::MIN_POSITIVE,
            5.0,
        )?;
        finite_in("speed_jitter", self.speed_jitter, 0.0, 0.5)?;
        finite_in(
            "turn_rate_radps",
            self.turn_rate_radps,
            f64::MIN_POSITIVE,
            20.0,
        )?;
        finite_in("wall_margin_m", self.wall_margin_m, 0.0, 1.0)?;
        finite_in("careful_clearance_m", self.careful_clearance_m, 0.0, 2.0)?;
        finite_in(
            "careful_speed_fraction",
            self.careful_speed_fraction,
            0.05,
            1.0,
        )?;
        finite_in("passage_width_m", self.passage_width_m, 0.0, 5.0)?;
        finite_in(
            "passage_speed_mps",
            self.passage_speed_mps,
            0.05,
            Self::MAX_WALKING_SPEED_MPS,
        )?;
        finite_in(
            "spin_above_rad",
            self.spin_above_rad,
            0.0,
            std::f64::consts::PI,
        )?;
        finite_in("spin_push_m", self.spin_push_m, 0.01, 0.3)?;
        finite_in(
            "three_point_above_rad",
            self.three_point_above_rad,
            0.0,
            std::f64::consts::PI,
        )?;
        if self.spin_above_rad > 0.0 && self.three_point_above_rad > 0.0 {
            return Err(super::invalid(
                "three_point_above_rad",
                format!(
                    "is {} with spin_above_rad {}: a person turns the robot at a hairpin one \
                     way, set one of them to 0",
                    self.three_point_above_rad, self.spin_above_rad
                ),
            ));
        }
        Ok(())
    }
}

/// The length of path over which a turn sharper than `spin_above_rad` makes a hairpin.
pub const HAIRPIN_WINDOW_M: f64 = 1.5;
/// The spin gesture's hand moves in {B}, after the hand has taken the gripper where it is:
/// the settle before, the lift, over the shoulder (as `sim/scenarios/spin-raised-arm.toml`),
/// then the sideways push, each over its time; undone in reverse once the robot faces the
/// way on.
const SPIN_SETTLE_S: f64 = 0.5;
const SPIN_LIFT_M: f64 = 0.35;
const SPIN_LIFT_S: f64 = 1.0;
const SPIN_OVER_B_M: [f64; 2] = [-0.55, 0.0];
const SPIN_OVER_S: f64 = 1.0;
const SPIN_PUSH_S: f64 = 0.5;
/// The person stops pushing this close to the heading they want (plus what the robot turns
/// in their reaction delay).
const SPIN_DONE_RAD: f64 = 0.08;
/// The robot having turned the wrong way by this since they pushed, the person pushes the
/// other way (at most twice).
const SPIN_WRONG_WAY_RAD: f64 = 0.15;
const SPIN_MAX_REVERSALS: u32 = 2;
/// After the gesture, the person walks on from the path point nearest the robot that it
/// faces within this, searched from the hairpin's apex to this far past its exit.
const RESUME_FACING_RAD: f64 = 0.4;
const RESUME_SEARCH_BEYOND_M: f64 = 1.0;
const RESUME_SEARCH_STEP_M: f64 = 0.02;
/// Time constant with which the person's lead point joins the path after a spin.
const RESUME_BLEND_TIME_S: f64 = 3.0;
/// Pushing longer than this without getting there, the person gives up and walks on.
const SPIN_GIVE_UP_S: f64 = 40.0;
/// The person starts the gesture once the robot has come (nearly) to rest behind them at
/// the turning spot: advancing along the path slower than this.
const SPIN_START_BELOW_MPS: f64 = 0.05;

/// Time constant with which the person's pace follows how near a wall the robot is (and
/// their planned pace at passages).
const CAREFUL_PACE_TIME_CONSTANT_S: f64 = 0.5;
/// The simulated participants slow down where the free width across their path is
/// narrower than this: through every door of the study's worlds (75 cm to 1 m), not in the
/// 1.2 m corridor. An assumption.
pub const SAMPLED_PASSAGE_WIDTH_M: f64 = 1.1;
/// Over this length of path before a passage the person slows down to their passage pace,
/// and over as much after it they pick up again (see [`GuideParams::passage_width_m`]).
pub const PASSAGE_RAMP_M: f64 = 1.0;
/// Spacing of the planned passage pace along the path.
const PASSAGE_SAMPLE_M: f64 = 0.05;
/// How far the person moves their hands off a wall per metre the robot is inside their
/// margin (half: a full step each time gave a limit cycle between the jambs of a 75 cm door).
const WALL_SHIFT_PER_SHORTFALL: f64 = 0.5;
/// Half-length of the chord whose direction the person takes as the path heading.
const HEADING_CHORD_HALF_M: f64 = 0.3;
/// How far back and ahead of its last projection the robot is looked for on the path.
const PROJECTION_WINDOW_M: (f64, f64) = (0.3, 0.8);
/// Where the person's body stands: this far ahead of their hands.
const BODY_AHEAD_OF_HANDS_M: f64 = 0.35;
/// The least the person expects of the robot, as a fraction of their walking speed: slower
/// than half of that and they pull harder, however long it has lasted.
const LEAST_EXPECTED_FRACTION: f64 = 0.2;
/// Time constant with which the person's hand, with its own mass, follows the gripper's
/// velocity (the damping acts on that): about 10 Hz.
const HAND_VELOCITY_TIME_CONSTANT_S: f64 = 0.016;
/// How fast a person speeds up walking (gait initiation takes about a second to a normal
/// pace).
const WALKING_ACCELERATION_MPS2: f64 = 1.0;
/// Time constant with which the person judges how fast the robot advances along the path.
const PROGRESS_RATE_TIME_CONSTANT_S: f64 = 0.3;

/// One hand-target sample, kept for the reaction delay.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Intent {
    t_s: f64,
    hands_xy: [Point2<f64>; 2],
    hands_vel_xy: [Vector2<f64>; 2],
}

/// The bounded spring-damper between a hand and a gripper: `f = k (hand − gripper) +
/// c (v_hand − v_gripper)`, scaled down to `max_force_n` if larger (direction kept). Zero for
/// non-finite inputs.
pub fn bounded_pull(
    hand_m: Vector3<f64>,
    hand_vel_mps: Vector3<f64>,
    gripper_m: Vector3<f64>,
    gripper_vel_mps: Vector3<f64>,
    spring_n_per_m: f64,
    damping_ns_per_m: f64,
    max_force_n: f64,
) -> Vector3<f64> {
    let f =
        (hand_m - gripper_m) * spring_n_per_m + (hand_vel_mps - gripper_vel_mps) * damping_ns_per_m;
    let norm = f.norm();
    if !norm.is_finite() {
        Vector3::zeros()
    } else if norm > max_force_n {
        f * (max_force_n / norm)
    } else {
        f
    }
}

/// The robot's yaw rate and centre velocity (world) from its pose at the last step
/// (`last`: when and where) to `pose` at `t_s`; zero without one or with no time between.
fn robot_rates(last: Option<(f64, Pose2)>, t_s: f64, pose: &Pose2) -> (f64, Vector2<f64>) {
    match last {
        Some((t0, q)) if t_s > t0 => {
            let dt = t_s - t0;
            (
                wrap_angle(pose.yaw_rad - q.yaw_rad) / dt,
                (pose.position() - q.position()) / dt,
            )
        }
        _ => (0.0, Vector2::zeros()),
    }
}

/// A hand's grip on a gripper as stiff and damped as the person's arm, vertically and
/// horizontally.
fn arm_grip(p: &GuideParams) -> Grip {
    Grip {
        stiffness_n_per_m: p.spring_n_per_m,
        damping_ns_per_m: p.damping_ns_per_m,
        planar_stiffness_n_per_m: p.spring_n_per_m,
        planar_damping_ns_per_m: p.damping_ns_per_m,
    }
}

/// The force (world frame) of a hand that holds a gripper at `held_b_m` in `{B}` through
/// `grip`, moving with the robot (the robot's centre velocity, world, and yaw rate in
/// `robot_rates`): the gripper's position and velocity (`gripper_world`, world) relative to
/// the robot, the force scaled down to `max_force_n` if larger (direction kept).
fn grip_on_robot(
    pose: &Pose2,
    robot_rates: (Vector2<f64>, f64),
    gripper_world: (Vector3<f64>, Vector3<f64>),
    held_b_m: &Vector3<f64>,
    grip: &Grip,
    max_force_n: f64,
) -> Vector3<f64> {
    let (centre_vel, yaw_rate) = robot_rates;
    let (g, v) = gripper_world;
    let g_b = pose.body_from_world(Point2::new(g.x, g.y)).coords;
    let r_w = Vector2::new(g.x, g.y) - pose.position().coords;
    let v_rel_w = Vector2::new(v.x, v.y) - centre_vel - Vector2::new(-r_w.y, r_w.x) * yaw_rate;
    let (sn, cs) = pose.yaw_rad.sin_cos();
    let v_rel_b = Vector3::new(
        cs * v_rel_w.x + sn * v_rel_w.y,
        -sn * v_rel_w.x + cs * v_rel_w.y,
        v.z,
    );
    let mut f_b = grip.force_base_n(&Vector3::new(g_b.x, g_b.y, g.z), held_b_m, &v_rel_b);
    let n = f_b.norm();
    if n > max_force_n {
        f_b *= max_force_n / n;
    }
    Vector3::new(cs * f_b.x - sn * f_b.y, sn * f_b.x + cs * f_b.y, f_b.z)
}

/// A person walking a path while holding the robot's grippers.
///
/// The model, each step:
///
/// 1. The robot's centre is projected on the path near where it was last (`s_robot`).
/// 2. The person's lead point `s_p` moves at up to their walking speed towards
///    `s_robot + lead`, speeding up at 1 m/s², never further (they wait for a robot that does
///    not follow; they step back with one that backs off), and their lead heading turns
///    (rate-limited) to the path's heading there.
///    `s_robot` here is the further of the centre's projection and the held grippers'
///    (see `held_progress_m`): with one hand, the person walks on while the robot's hand
///    follows, even if its centre lags.
///
///    The lead is how hard the person pulls, and they choose it by feel (the paper, section
///    V: the speed limit "is clearly felt when an operator pulls the arms harder than
///    necessary"). They want the pull `F* = comfortable_pull_n + effort (max_force_n −
///    comfortable_pull_n)` along their heading (in the hand that pulls hardest), and correct the
///    lead towards it, `d lead/dt = (F* − F_along) / (k pull_adjust_time_s)` within
///    `[0, lead_m]`: a robot that keeps up sets the pace, the person walks with it at the
///    comfortable pull. `effort` (0..1) rises over `effort_time_s` once the robot has
///    advanced along the path (filtered over 0.3 s) slower than `sluggish_fraction` of the
///    walking speed for longer than `patience_s`, and falls back as fast once it does not:
///    a robot that lags, stops or is stuck is pulled harder, up to the force limit.
/// 3. Their hand targets are where the grippers would be if the robot stood at that lead
///    pose: the grippers' positions in `{B}` latched at the first step (laterally spaced like
///    the grippers), at the grippers' current height.
/// 4. The target is delayed by `reaction_delay_s` (a buffer of past targets), and each held
///    gripper receives [`bounded_pull`] towards it. Vertically the hand goes with the gripper
///    (no vertical force).
///
/// **Turning on the spot** (`spin_above_rad` > 0): where the path doubles back (its
/// heading turns by more than `spin_above_rad` within [`HAIRPIN_WINDOW_M`]; the U-turn's
/// end), the person does not walk the robot round the turn. They walk to the turning spot
/// (the hairpin's apex) and no further and wait for the robot to come to rest (advancing
/// slower than 5 cm/s). With one hand they take a gripper (the one pushed outward when they
/// hold both), move it to its rest position (0.5 s), lift it 0.35 m (1 s) and, at the
/// height reached, 0.55 m back over the shoulder (1 s), while the other hand braces the
/// robot (it pushes its gripper against the raised hand's horizontal force, so that the
/// lift does not guide the robot off). Then they push the raised gripper `spin_push_m`
/// sideways round the pan axis (0.5 s) and hold it there, walking round with the robot, the
/// other hand off; the push is reversed if the robot turns 0.15 rad the wrong way (twice at
/// most). When they see the robot face the path's heading after the hairpin (within 0.08
/// rad plus what it turns in their reaction delay; they give up after 40 s) they undo the
/// moves in reverse, bracing again, and walk on from the point of the rest of the path
/// nearest the robot that it faces (within 0.4 rad), their lead frame starting on the robot
/// as it stands and joining the path over 3 s; the path behind that point is not looked at
/// again. The hand holds the raised gripper through a grip as stiff and damped as their arm
/// (`spring_n_per_m`, `damping_ns_per_m`), relative to the moving robot, the force bounded
/// by `max_force_n`: the scripted `spin-raised-arm` gesture done by the simulated person.
///
/// **A three-point turn** (`three_point_above_rad` > 0; the paper's Fig. 6(b), "making the
/// robot move forward and backward"): at such a hairpin the person walks to where its
/// window begins (half of [`HAIRPIN_WINDOW_M`] before the apex, leaving the room ahead) and
/// waits for the robot to come to rest. Then they drive it in legs, forward first, their
/// hands on the grippers through a grip as stiff and damped as their arm, relative to the
/// moving robot, at the grippers' rest height: both hands moved along the robot's heading
/// by a reach corrected by feel towards half their comfortable pull (the mean over the
/// held hands along the way the robot should go: a manoeuvre is slow) and, holding both,
/// their frame twisted about the robot's centre towards the turn (one hand forward, the
/// other back); holding one, that hand pushed sideways towards the turn by as much, and
/// only while pulling (pushed back and sideways at once, the compliant arm turns the side
/// push into a forward pull and the robot does not back). The twist starts at 0.1 rad and
/// is corrected by feel towards the robot turning at 0.5 rad/s while it moves, at most 0.3
/// rad. They change direction (over 0.6 s, through holding still) a reaction delay after
/// they see a wall on the way (the direction from the robot's nearest point to its wall
/// within 60° of the way it drives) nearer than their wall margin plus what the robot
/// covers in their reaction delay and one more second (it takes it about that to stop and
/// steer its wheels round), after the robot has not moved for 2 s, and, backing, once it has
/// backed 0.6 m in the leg or turned 0.2 rad the wrong way; each leg lasts 1 s at least. Off
/// a wall closer than their margin they move the hands away by half the shortfall, as when
/// walking. They turn the robot the way the path turns, even past its heading. When they
/// see the robot face the path's heading after the hairpin within 0.3 rad (plus what it
/// turns in their reaction delay) they walk on as after the spin gesture; after 10 changes
/// of direction, or 60 s, they give up and walk the robot round the turn as drawn, from
/// where they began. Every value here is an assumption (docs/SCENARIOS.md, "Three-point
/// turns").
///
/// The seed varies the walking speed from segment to segment by `±speed_jitter`.
#[derive(Debug, Clone)]
pub struct Guide {
    params: GuideParams,
    hold: Hold,
    path: PathTrack,
    segment_speed: Vec<f64>,
    started: bool,
    s_person_m: f64,
    walk_mps: f64,
    felt_gripper_vel: [Vector3<f64>; 2],
    t_start_s: f64,
    s_robot_m: f64,
    heading_rad: f64,
    lead_now_m: f64,
    effort: f64,
    expected_mps: f64,
    sluggish_for_s: f64,
    progress_rate_mps: f64,
    s_ref_m: f64,
    robot_xy: Point2<f64>,
    offsets_base: [Vector2<f64>; 2],
    /// The grippers' heights at the first step (at rest).
    rest_z_m: [f64; 2],
    last_hands_xy: Option<[Point2<f64>; 2]>,
    intents: VecDeque<Intent>,
    hands: [Option<Vector3<f64>>; 2],
    forces: [Option<Vector3<f64>>; 2],
    peak_force_n: f64,
    rejected_inputs: u64,
    seen_wall: Option<SeenWall>,
    careful: f64,
    /// The planned speed cap at passages, m/s, one per [`PASSAGE_SAMPLE_M`] of path from
    /// its start (empty: none planned).
    passage_cap_mps: Vec<f64>,
    hairpins: Vec<Hairpin>,
    next_hairpin: usize,
    spin: Option<Spin>,
    spins: u32,
    /// Added to the lead point (world): where the robot stood off the path when the person
    /// walked on after a spin, fading over `RESUME_BLEND_TIME_S`.
    lead_offset_m: Vector2<f64>,
    /// The path before this is behind the person (a hairpin they turned the robot at on
    /// the spot): neither they nor the robot are looked for there again.
    s_floor_m: f64,
    three_point: Option<ThreePoint>,
    three_point_turns: u32,
    three_point_legs: u32,
}

/// The spin gesture in progress (see [`Guide`]).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Spin {
    hairpin: Hairpin,
    /// The raised arm (0 left, 1 right).
    arm: usize,
    t0_s: f64,
    /// Where the hand took the gripper, {B}.
    taken_b_m: Vector3<f64>,
    target_yaw_rad: f64,
    /// The push along {B}'s y: positive turns the robot clockwise.
    push_b_m: f64,
    /// When the person saw the robot face the way on (or gave up), s.
    reached_s: Option<f64>,
    /// The robot's pose at the last step, for its rates.
    last: Option<(f64, Pose2)>,
    /// Whether the other hand braces the robot (while the raised arm is below the spin
    /// threshold; never when it holds nothing).
    bracing: bool,
    /// Times the person reversed the push because the robot turned the wrong way.
    reversals: u32,
    /// The robot's heading when the push (or its last reversal) was complete.
    pushed_from_yaw_rad: Option<f64>,
    /// Where the lift left the gripper, {B}.
    lifted_b_m: Option<Vector3<f64>>,
}

/// What the person sees of the nearest wall: the robot's point nearest to it, the wall's
/// point, their distance.
#[derive(Debug, Clone, Copy, PartialEq)]
struct SeenWall {
    robot: Point2<f64>,
    wall: Point2<f64>,
    distance_m: f64,
}

impl Guide {
    /// A guide at the start of `path`, who will grab the grippers at the first step.
    pub fn new(
        params: GuideParams,
        path: Vec<Point2<f64>>,
        hold: Hold,
        seed: u64,
    ) -> Result<Self, PeopleError> {
        params.validate()?;
        let path = PathTrack::new(path)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let j = params.speed_jitter;
        let segment_speed = (0..path.segment_count())
            .map(|_| {
                let factor = if j > 0.0 {
                    rng.random_range(1.0 - j..=1.0 + j)
                } else {
                    1.0
                };
                (params.walking_speed_mps * factor).min(GuideParams::MAX_WALKING_SPEED_MPS)
            })
            .collect();
        let start = path.point_at(0.0);
        let heading_rad = path.chord_heading(0.0, HEADING_CHORD_HALF_M);
        Ok(Guide {
            params,
            hold,
            segment_speed,
            started: false,
            s_person_m: 0.0,
            walk_mps: 0.0,
            felt_gripper_vel: [Vector3::zeros(); 2],
            t_start_s: 0.0,
            s_robot_m: 0.0,
            heading_rad,
            lead_now_m: (params.comfortable_pull_n / params.spring_n_per_m).min(params.lead_m),
            effort: 0.0,
            expected_mps: params.walking_speed_mps,
            sluggish_for_s: 0.0,
            progress_rate_mps: 0.0,
            s_ref_m: 0.0,
            robot_xy: start,
            offsets_base: [Vector2::zeros(); 2],
            rest_z_m: [0.0; 2],
            last_hands_xy: None,
            intents: VecDeque::new(),
            hands: [None; 2],
            forces: [None; 2],
            peak_force_n: 0.0,
            rejected_inputs: 0,
            seen_wall: None,
            careful: 1.0,
            passage_cap_mps: Vec::new(),
            hairpins: if params.spin_above_rad > 0.0 {
                path.hairpins(HAIRPIN_WINDOW_M, params.spin_above_rad)
            } else if params.three_point_above_rad > 0.0 {
                path.hairpins(HAIRPIN_WINDOW_M, params.three_point_above_rad)
            } else {
                Vec::new()
            },
            next_hairpin: 0,
            spin: None,
            spins: 0,
            lead_offset_m: Vector2::zeros(),
            s_floor_m: 0.0,
            three_point: None,
            three_point_turns: 0,
            three_point_legs: 0,
            path,
        })
    }

    /// Plans where the person slows down: `width_m(p, heading_rad)` is the free width of
    /// the world across a line through `p` square to `heading_rad` (wall to wall; infinite
    /// or non-finite: open). Along the path, every [`PASSAGE_SAMPLE_M`], the person's speed
    /// is capped at `passage_speed_mps` where that width (square to the path's heading) is
    /// below `passage_width_m`, the cap rising linearly to the fastest walk
    /// ([`GuideParams::MAX_WALKING_SPEED_MPS`], no cap) over [`PASSAGE_RAMP_M`] either side
    /// of such a stretch. Does nothing when `passage_width_m` is 0.
    pub fn slow_at_passages(mut self, width_m: impl Fn(Point2<f64>, f64) -> f64) -> Self {
        let p = self.params;
        if p.passage_width_m <= 0.0 {
            return self;
        }
        let n = (self.path.length_m() / PASSAGE_SAMPLE_M).ceil() as usize + 1;
        let free = GuideParams::MAX_WALKING_SPEED_MPS;
        let mut cap: Vec<f64> = (0..n)
            .map(|i| {
                let s = i as f64 * PASSAGE_SAMPLE_M;
                let heading = self.path.chord_heading(s, HEADING_CHORD_HALF_M);
                let w = width_m(self.path.point_at(s), heading);
                if w.is_finite() && w < p.passage_width_m {
                    p.passage_speed_mps
                } else {
                    free
                }
            })
            .collect();
        // The lower envelope of cones of slope (free − passage) / ramp under every passage
        // sample: two sweeps, forward (picking up after) and backward (slowing before).
        let step = (free - p.passage_speed_mps) * PASSAGE_SAMPLE_M / PASSAGE_RAMP_M;
        for i in 1..n {
            cap[i] = cap[i].min(cap[i - 1] + step);
        }
        for i in (0..n.saturating_sub(1)).rev() {
            cap[i] = cap[i].min(cap[i + 1] + step);
        }
        self.passage_cap_mps = cap;
        self
    }

    /// The planned speed cap at `s_m` along the path, m/s
    /// ([`GuideParams::MAX_WALKING_SPEED_MPS`] where none is planned).
    pub fn passage_speed_cap_mps(&self, s_m: f64) -> f64 {
        let cap = &self.passage_cap_mps;
        if cap.is_empty() {
            return GuideParams::MAX_WALKING_SPEED_MPS;
        }
        let x = (s_m / PASSAGE_SAMPLE_M).clamp(0.0, (cap.len() - 1) as f64);
        let i = (x.floor() as usize).min(cap.len() - 1);
        let j = (i + 1).min(cap.len() - 1);
        cap[i] + (cap[j] - cap[i]) * (x - i as f64)
    }

    /// What the person sees before the next step: the robot's clearance (its point nearest
    /// to a wall, the wall's, their distance; `None` or a non-finite value: no wall in
    /// sight). They act on it with their reaction delay, like on everything they see.
    pub fn see_wall(&mut self, robot_point: Point2<f64>, wall_point: Point2<f64>, distance_m: f64) {
        let finite = robot_point
            .iter()
            .chain(wall_point.iter())
            .all(|v| v.is_finite())
            && distance_m.is_finite();
        self.seen_wall = finite.then_some(SeenWall {
            robot: robot_point,
            wall: wall_point,
            distance_m,
        });
    }

    /// Advances the person to time `t_s` (the step lasted `dt_s`) and returns the force on
    /// each gripper (left, right) in the world frame, `None` for a gripper not held. Inputs
    /// that are not finite leave the person where they were and yield zero forces (counted
    /// in [`Guide::rejected_inputs`]).
    pub fn step(
        &mut self,
        t_s: f64,
        dt_s: f64,
        robot_pose: &Pose2,
        grippers_world_m: [Vector3<f64>; 2],
        grippers_vel_world_mps: [Vector3<f64>; 2],
    ) -> [Option<Vector3<f64>>; 2] {
        let finite = t_s.is_finite()
            && dt_s.is_finite()
            && dt_s >= 0.0
            && robot_pose.x_m.is_finite()
            && robot_pose.y_m.is_finite()
            && robot_pose.yaw_rad.is_finite()
            && grippers_world_m
                .iter()
                .all(|g| g.iter().all(|v| v.is_finite()))
            && grippers_vel_world_mps
                .iter()
                .all(|g| g.iter().all(|v| v.is_finite()));
        if !finite {
            self.rejected_inputs += 1;
            self.forces = std::array::from_fn(|i| self.hold.holds(i).then(Vector3::zeros));
            return self.forces;
        }
        let robot_xy = robot_pose.position();
        self.robot_xy = robot_xy;
        let p = self.params;
        if self.spin.is_some()
            && let Some(forces) =
                self.spin_step(t_s, robot_pose, &grippers_world_m, &grippers_vel_world_mps)
        {
            return forces;
        }
        if self.three_point.is_some()
            && let Some(forces) = self.three_point_step(
                t_s,
                dt_s,
                robot_pose,
                &grippers_world_m,
                &grippers_vel_world_mps,
            )
        {
            return forces;
        }

        // 1. Where the robot is along the path.
        let first_step = !self.started;
        if first_step {
            self.t_start_s = t_s;
            self.started = true;
            self.offsets_base = std::array::from_fn(|i| {
                robot_pose
                    .body_from_world(Point2::new(grippers_world_m[i].x, grippers_world_m[i].y))
                    .coords
            });
            self.rest_z_m = grippers_world_m.map(|g| g.z);
            self.s_robot_m = self
                .path
                .project_within(robot_xy, 0.0, PROJECTION_WINDOW_M.1)
                .0;
            self.s_person_m = self.s_robot_m;
            self.heading_rad = self
                .path
                .chord_heading(self.s_person_m, HEADING_CHORD_HALF_M);
            // Until they react, the person's hands just hold the grippers where they are.
            self.intents.push_back(Intent {
                t_s,
                hands_xy: grippers_world_m.map(|g| Point2::new(g.x, g.y)),
                hands_vel_xy: [Vector2::zeros(); 2],
            });
        } else {
            let s = self.s_robot_m;
            self.s_robot_m = self
                .path
                .project_within(
                    robot_xy,
                    (s - PROJECTION_WINDOW_M.0).max(self.s_floor_m),
                    s + PROJECTION_WINDOW_M.1,
                )
                .0;
        }

        // 2. The person walks, but no further than their lead ahead of the robot, judged by
        //    its centre or by the grippers in their hands, whichever has come further. The
        //    lead follows the pull they feel (the forces of the last step).
        let s_held = self.held_progress_m(&grippers_world_m);
        // Near a wall the person walks carefully, their pace following over a step or two
        // (not the clearance's every flicker as the nearest point moves over the robot).
        let careful = match self.seen_wall {
            Some(w) if w.distance_m < p.careful_clearance_m => {
                let f = p.careful_speed_fraction;
                f + (1.0 - f) * (w.distance_m / p.careful_clearance_m).max(0.0)
            }
            _ => 1.0,
        };
        let pace_mps = self.segment_speed[self.path.segment_index(self.s_person_m)];
        // And at a passage ahead, as they planned it.
        let careful = careful.min(self.passage_speed_cap_mps(self.s_person_m) / pace_mps);
        if dt_s > 0.0 {
            self.careful +=
                (careful - self.careful) * (dt_s / CAREFUL_PACE_TIME_CONSTANT_S).min(1.0);
        }
        let speed = pace_mps * self.careful;
        let s_ref = self.s_robot_m.max(s_held);
        if dt_s > 0.0 && !first_step {
            let raw_rate = (s_ref - self.s_ref_m) / dt_s;
            let a = (dt_s / PROGRESS_RATE_TIME_CONSTANT_S).min(1.0);
            self.progress_rate_mps += (raw_rate - self.progress_rate_mps) * a;
            // What the person expects of the robot: their own pace at first, lowered once
            // pulling as hard as they will has not brought it there.
            let rate = self.progress_rate_mps;
            self.expected_mps = self.expected_mps.max(rate).min(speed);
            if self.effort >= 1.0 {
                self.expected_mps +=
                    (rate.max(0.0) - self.expected_mps) * (dt_s / p.effort_time_s).min(1.0);
            }
            self.expected_mps = self.expected_mps.max(LEAST_EXPECTED_FRACTION * speed);
            self.sluggish_for_s = if rate < p.sluggish_fraction * self.expected_mps {
                self.sluggish_for_s + dt_s
            } else {
                0.0
            };
            let de = dt_s / p.effort_time_s;
            let impatient = self.sluggish_for_s > p.patience_s;
            self.effort = (self.effort + if impatient { de } else { -de }).clamp(0.0, 1.0);
            let wanted_n =
                p.comfortable_pull_n + self.effort * (p.max_force_n - p.comfortable_pull_n);
            // Corrected by feel, so only once the hands act (after the reaction delay).
            let felt_n = self.felt_pull_n();
            let acting = t_s - self.t_start_s >= p.reaction_delay_s;
            self.lead_now_m = (self.lead_now_m
                + if acting {
                    (wanted_n - felt_n) / p.spring_n_per_m * (dt_s / p.pull_adjust_time_s)
                } else {
                    0.0
                })
            .clamp(0.0, p.lead_m);
        }
        self.s_ref_m = s_ref;
        // Where the path doubles back and they turn the robot on the spot, the person walks
        // to the turning spot and no further.
        let pending = self.hairpins.get(self.next_hairpin).copied();
        let goal = (s_ref + self.lead_now_m)
            .min(self.path.length_m())
            .min(pending.map_or(f64::INFINITY, |h| self.turning_spot_m(&h)));
        // Walking: towards the goal at up to the walking speed, speeding up at a person's
        // acceleration; they stop at the goal at once.
        let to_go = goal - self.s_person_m;
        let wanted = if dt_s > 0.0 {
            (to_go / dt_s).clamp(-speed, speed)
        } else {
            0.0
        };
        let dv = WALKING_ACCELERATION_MPS2 * dt_s;
        self.walk_mps = if wanted.abs() > self.walk_mps.abs() && wanted * self.walk_mps >= 0.0 {
            wanted.clamp(self.walk_mps - dv, self.walk_mps + dv)
        } else {
            wanted
        };
        self.s_person_m = (self.s_person_m + self.walk_mps * dt_s).max(self.s_floor_m);
        if let Some(h) = pending
            && self.s_person_m >= self.turning_spot_m(&h) - 1e-6
            && self.progress_rate_mps < SPIN_START_BELOW_MPS
        {
            if p.three_point_above_rad > 0.0 {
                self.start_three_point(t_s, robot_pose, h);
            } else {
                self.start_spin(t_s, robot_pose, &grippers_world_m, h);
            }
        }
        let want = self
            .path
            .chord_heading(self.s_person_m, HEADING_CHORD_HALF_M);
        let turn = p.turn_rate_radps * dt_s;
        self.heading_rad =
            wrap_angle(self.heading_rad + wrap_angle(want - self.heading_rad).clamp(-turn, turn));

        // 3. Hand targets at the lead pose.
        //    A robot closer to a wall than the margin is pulled off it: both hands move away
        //    from the wall by the shortfall (at the wall point, along the robot's way out;
        //    overlapping, along the wall's normal is unknown, so away from the wall point).
        if dt_s > 0.0 {
            self.lead_offset_m *= 1.0 - (dt_s / RESUME_BLEND_TIME_S).min(1.0);
        }
        let lead = self.lead_pose();
        let away = match self.seen_wall {
            Some(w) if w.distance_m < p.wall_margin_m => {
                let d = w.robot - w.wall;
                let n = d.norm();
                if n > 1e-9 {
                    d * (WALL_SHIFT_PER_SHORTFALL * (p.wall_margin_m - w.distance_m) / n)
                } else {
                    let from = robot_xy - w.wall;
                    let m = from.norm();
                    if m > 1e-9 {
                        from * (WALL_SHIFT_PER_SHORTFALL * p.wall_margin_m / m)
                    } else {
                        Vector2::zeros()
                    }
                }
            }
            _ => Vector2::zeros(),
        };
        let hands_xy: [Point2<f64>; 2] = std::array::from_fn(|i| {
            lead.world_from_body(Point2::from(self.offsets_base[i])) + away
        });
        let hands_vel_xy = match self.last_hands_xy {
            Some(prev) if dt_s > 0.0 => std::array::from_fn(|i| (hands_xy[i] - prev[i]) / dt_s),
            _ => [Vector2::zeros(); 2],
        };
        self.last_hands_xy = Some(hands_xy);
        self.intents.push_back(Intent {
            t_s,
            hands_xy,
            hands_vel_xy,
        });

        // 4. Act on the intent from reaction_delay_s ago (the oldest one until then).
        let acting_on = t_s - p.reaction_delay_s + 1e-9;
        while self.intents.len() >= 2 && self.intents[1].t_s <= acting_on {
            self.intents.pop_front();
        }
        let intent = self.intents[0];
        for i in 0..2 {
            if !self.hold.holds(i) {
                self.hands[i] = None;
                self.forces[i] = None;
                continue;
            }
            let g = grippers_world_m[i];
            // The hand feels the gripper's velocity through its own mass: low-passed.
            let a = (dt_s / HAND_VELOCITY_TIME_CONSTANT_S).min(1.0);
            self.felt_gripper_vel[i] += (grippers_vel_world_mps[i] - self.felt_gripper_vel[i]) * a;
            let gv = self.felt_gripper_vel[i];
            let hand = Vector3::new(intent.hands_xy[i].x, intent.hands_xy[i].y, g.z);
            let hand_vel = Vector3::new(intent.hands_vel_xy[i].x, intent.hands_vel_xy[i].y, gv.z);
            let f = bounded_pull(
                hand,
                hand_vel,
                g,
                gv,
                p.spring_n_per_m,
                p.damping_ns_per_m,
                p.max_force_n,
            );
            self.peak_force_n = self.peak_force_n.max(f.norm());
            self.hands[i] = Some(hand);
            self.forces[i] = Some(f);
        }
        self.forces
    }

    /// The robot has come to rest at a hairpin's turning spot: the person takes a gripper
    /// for the spin gesture (the one pushed outward when they hold both), to turn the robot
    /// the shorter way to the path's heading after the hairpin.
    fn start_spin(
        &mut self,
        t_s: f64,
        pose: &Pose2,
        grippers_world_m: &[Vector3<f64>; 2],
        hairpin: Hairpin,
    ) {
        let target_yaw_rad = self
            .path
            .chord_heading(hairpin.exit_m, HEADING_CHORD_HALF_M);
        let left = wrap_angle(target_yaw_rad - pose.yaw_rad);
        if left.abs() <= SPIN_DONE_RAD {
            self.next_hairpin += 1;
            return;
        }
        // A raised hand is behind its shoulder's pan axis: pushed along +y in {B} it turns
        // the robot clockwise, whichever arm it is.
        let push_b_m = -left.signum() * self.params.spin_push_m;
        let arm = match self.hold {
            Hold::Left => 0,
            Hold::Right => 1,
            // Outward: +y for the left arm, −y for the right.
            Hold::Both => usize::from(push_b_m < 0.0),
        };
        let g = grippers_world_m[arm];
        let taken = pose.body_from_world(Point2::new(g.x, g.y));
        let other = 1 - arm;
        self.spin = Some(Spin {
            hairpin,
            arm,
            t0_s: t_s,
            taken_b_m: Vector3::new(taken.x, taken.y, g.z),
            target_yaw_rad,
            push_b_m,
            reached_s: None,
            last: None,
            bracing: self.hold.holds(other),
            reversals: 0,
            pushed_from_yaw_rad: None,
            lifted_b_m: None,
        });
    }

    /// One step of the spin gesture: the forces of the hand that holds the raised gripper
    /// and of the other (bracing the robot while the raised arm is below the spin
    /// threshold, letting go while it pushes), or `None` once the gesture is over and the
    /// person walks on (this step then goes on as a walking one).
    fn spin_step(
        &mut self,
        t_s: f64,
        pose: &Pose2,
        grippers_world_m: &[Vector3<f64>; 2],
        grippers_vel_world_mps: &[Vector3<f64>; 2],
    ) -> Option<[Option<Vector3<f64>>; 2]> {
        let p = self.params;
        let mut spin = self.spin?;
        // The robot's rates, from its last pose.
        let (yaw_rate, centre_vel) = robot_rates(spin.last, t_s, pose);
        spin.last = Some((t_s, *pose));
        let t_lift = spin.t0_s + SPIN_SETTLE_S;
        let t_over = t_lift + SPIN_LIFT_S;
        let t_push = t_over + SPIN_OVER_S;
        let done = |t: f64| {
            let ramp = |from: f64, len: f64| ((t - from) / len).clamp(0.0, 1.0);
            [
                ramp(t_lift, SPIN_LIFT_S),
                ramp(t_over, SPIN_OVER_S),
                ramp(t_push, SPIN_PUSH_S),
            ]
        };
        let other = 1 - spin.arm;
        if spin.reached_s.is_none() {
            // What they see of the heading is a reaction delay old: they stop that much early.
            let left = wrap_angle(spin.target_yaw_rad - pose.yaw_rad);
            let close = left.abs() < SPIN_DONE_RAD + yaw_rate.abs() * p.reaction_delay_s;
            let pushed = t_s >= t_push + SPIN_PUSH_S;
            if (pushed && close) || t_s - spin.t0_s > SPIN_GIVE_UP_S {
                spin.reached_s = Some(t_s);
                // The other hand takes its gripper again, to brace the robot while the arm
                // comes down.
                spin.bracing = self.hold.holds(other);
            } else if pushed {
                // Pushing, the other hand lets go (a lowered arm does not count in a spin).
                spin.bracing = false;
                // Turning the wrong way (the raised hand is not where they think): they push
                // the other way.
                // Judged by how far it has turned since they pushed, not by its rate (the
                // wheels take a second to steer round for a rotation).
                let wanted = -spin.push_b_m.signum();
                let from = *spin.pushed_from_yaw_rad.get_or_insert(pose.yaw_rad);
                if wrap_angle(pose.yaw_rad - from) * wanted < -SPIN_WRONG_WAY_RAD
                    && spin.reversals < SPIN_MAX_REVERSALS
                {
                    spin.push_b_m = -spin.push_b_m;
                    spin.reversals += 1;
                    spin.pushed_from_yaw_rad = Some(pose.yaw_rad);
                }
            }
        }
        let [lift, over, push] = match spin.reached_s {
            None => done(t_s),
            // Undone in reverse: the push, then over the shoulder, then the lift.
            Some(r) => {
                let [l, o, u] = done(r);
                let ramp = |from: f64, len: f64| ((t_s - from) / len).clamp(0.0, 1.0);
                let t_back = r + SPIN_PUSH_S;
                let t_down = t_back + SPIN_OVER_S;
                if t_s >= t_down + SPIN_LIFT_S {
                    self.end_spin(t_s, pose, spin.hairpin, grippers_world_m);
                    return None;
                }
                [
                    l * (1.0 - ramp(t_down, SPIN_LIFT_S)),
                    o * (1.0 - ramp(t_back, SPIN_OVER_S)),
                    u * (1.0 - ramp(r, SPIN_PUSH_S)),
                ]
            }
        };
        // The hand holds the gripper through a grip as stiff as the person's arm, moving
        // with the robot (they walk round with it): the gripper's position and velocity
        // relative to the robot, in {B}.
        let i = spin.arm;
        let g = grippers_world_m[i];
        let g_b = pose.body_from_world(Point2::new(g.x, g.y)).coords;
        // Horizontally: from where the hand took it to where the gripper rests (latched at
        // the start) during the settle, held there while lifting (as the scripted gesture;
        // letting the arm swing free while lifting, or moving it back as it rises, ends in
        // raised poses whose short lever about the pan axis turns the robot at a third of
        // the rate or the wrong way), then from where the lift left it to over the
        // shoulder, then the push. Undone in reverse.
        if lift >= 1.0 && spin.lifted_b_m.is_none() {
            spin.lifted_b_m = Some(Vector3::new(g_b.x, g_b.y, g.z));
        }
        self.spin = Some(spin);
        let settle = ((t_s - spin.t0_s) / SPIN_SETTLE_S).clamp(0.0, 1.0);
        let rest = self.offsets_base[i];
        let taken = spin.taken_b_m.xy();
        let lifted = spin.lifted_b_m.map_or(g_b, |l| l.xy());
        let raised = rest + Vector2::from(SPIN_OVER_B_M);
        let target_xy = if over > 0.0 || push > 0.0 {
            lifted + (raised - lifted) * over + Vector2::new(0.0, spin.push_b_m) * push
        } else {
            taken + (rest - taken) * settle
        };
        // Vertically: up by the lift (as far as the arm goes), then at the height reached.
        let z0 = spin.taken_b_m.z;
        let z = match spin.lifted_b_m {
            Some(l) if over > 0.0 || push > 0.0 => l.z,
            Some(l) => z0 + (l.z - z0) * lift,
            None => z0 + SPIN_LIFT_M * lift,
        };
        let held_b = Vector3::new(target_xy.x, target_xy.y, z);
        let grip = arm_grip(&p);
        let f_w = grip_on_robot(
            pose,
            (centre_vel, yaw_rate),
            (g, grippers_vel_world_mps[i]),
            &held_b,
            &grip,
            p.max_force_n,
        );
        let held_w = pose.world_from_body(Point2::new(held_b.x, held_b.y));
        self.peak_force_n = self.peak_force_n.max(f_w.norm());
        self.hands = [None; 2];
        self.forces = [None; 2];
        self.hands[i] = Some(Vector3::new(held_w.x, held_w.y, held_b.z));
        self.forces[i] = Some(f_w);
        // The other hand braces the robot: it pushes or pulls its gripper against the
        // raised hand's horizontal force, so that the raised arm's pull below the spin
        // threshold does not walk the robot off (the arm is too soft for a hand merely
        // holding still to resist). The pair's moment turns the robot the way the push
        // will: the raised arm is the one pushed outward.
        if spin.bracing {
            let g = grippers_world_m[other];
            let mut f = Vector3::new(-f_w.x, -f_w.y, 0.0);
            let n = f.norm();
            if n > p.max_force_n {
                f *= p.max_force_n / n;
            }
            self.peak_force_n = self.peak_force_n.max(f.norm());
            self.hands[other] = Some(g);
            self.forces[other] = Some(f);
        }
        Some(self.forces)
    }

    /// The gesture is over: the person walks on (see [`Guide`]), taking the grippers again
    /// where they are (as at the start).
    fn end_spin(
        &mut self,
        t_s: f64,
        pose: &Pose2,
        hairpin: Hairpin,
        grippers_world_m: &[Vector3<f64>; 2],
    ) {
        self.spin = None;
        self.spins += 1;
        self.walk_on(t_s, pose, hairpin, grippers_world_m, hairpin.exit_m);
    }

    /// A manoeuvre at `hairpin` is over: the person walks on (see [`Guide`]), taking the
    /// grippers again where they are (as at the start); from `unfaced_m` along the path if
    /// the robot faces none of the points they look at.
    fn walk_on(
        &mut self,
        t_s: f64,
        pose: &Pose2,
        hairpin: Hairpin,
        grippers_world_m: &[Vector3<f64>; 2],
        unfaced_m: f64,
    ) {
        let p = self.params;
        self.next_hairpin += 1;
        // They walk on from the point of the rest of the path nearest the robot among those
        // it now faces (heading within 0.4 rad): not back round the turn, not from the
        // hairpin's exit with a yank.
        let mut s = unfaced_m;
        let mut best = f64::INFINITY;
        let mut k = 0u32;
        loop {
            let c = hairpin.apex_m + f64::from(k) * RESUME_SEARCH_STEP_M;
            if c > (hairpin.exit_m + RESUME_SEARCH_BEYOND_M).min(self.path.length_m()) {
                break;
            }
            k += 1;
            let facing =
                wrap_angle(self.path.chord_heading(c, HEADING_CHORD_HALF_M) - pose.yaw_rad).abs()
                    < RESUME_FACING_RAD;
            let d = (self.path.point_at(c) - pose.position()).norm();
            if facing && d < best {
                best = d;
                s = c;
            }
        }
        self.s_person_m = s;
        self.s_robot_m = s;
        self.s_ref_m = s;
        // Their lead frame starts on the robot as it stands and joins the path (the offset
        // fades, the heading turns at their turn rate).
        self.heading_rad = pose.yaw_rad;
        self.lead_offset_m = pose.position() - self.path.point_at(s);
        self.s_floor_m = s;
        self.walk_mps = 0.0;
        self.progress_rate_mps = 0.0;
        self.sluggish_for_s = 0.0;
        self.effort = 0.0;
        self.expected_mps = p.walking_speed_mps;
        self.lead_now_m = (p.comfortable_pull_n / p.spring_n_per_m).min(p.lead_m);
        self.last_hands_xy = None;
        self.intents.clear();
        self.intents.push_back(Intent {
            t_s,
            hands_xy: grippers_world_m.map(|g| Point2::new(g.x, g.y)),
            hands_vel_xy: [Vector2::zeros(); 2],
        });
    }

    /// How many times the person has turned the robot on the spot with the spin gesture.
    pub fn spins(&self) -> u32 {
        self.spins
    }

    /// Whether the person is doing the spin gesture now.
    pub fn spinning(&self) -> bool {
        self.spin.is_some()
    }

    /// Where the robot is along the path as the held grippers show it: the path projection
    /// of the mean, over the held grippers, of `gripper − R(heading) offset` (the centre
    /// the robot would have if it were turned like the person's lead frame). With one hand,
    /// a robot yawed so that its gripper is already where the person wants it would otherwise
    /// leave them waiting for a centre that never comes. Searched near the person (the
    /// grippers are near the hands), not near the centre's projection.
    fn held_progress_m(&self, grippers_world_m: &[Vector3<f64>; 2]) -> f64 {
        let (s, c) = self.heading_rad.sin_cos();
        let held: Vec<Vector2<f64>> = (0..2)
            .filter(|&i| self.hold.holds(i))
            .map(|i| {
                let o = self.offsets_base[i];
                Vector2::new(grippers_world_m[i].x, grippers_world_m[i].y)
                    - Vector2::new(c * o.x - s * o.y, s * o.x + c * o.y)
            })
            .collect();
        let centre = held.iter().sum::<Vector2<f64>>() / held.len().max(1) as f64;
        self.path
            .project_within(
                Point2::from(centre),
                (self.s_person_m - self.params.lead_m - PROJECTION_WINDOW_M.0).max(self.s_floor_m),
                self.s_person_m + PROJECTION_WINDOW_M.1,
            )
            .0
    }

    /// The pull the person feels: the component along their heading of the last step's
    /// forces, the larger over the held grippers (the hand that pulls hardest; the outer
    /// one in a turn). Negative when the robot pushes into their hands.
    fn felt_pull_n(&self) -> f64 {
        let (s, c) = self.heading_rad.sin_cos();
        self.forces
            .iter()
            .flatten()
            .map(|f| c * f.x + s * f.y)
            .fold(f64::NEG_INFINITY, f64::max)
            .max(-self.params.max_force_n)
    }

    /// How far ahead of the robot the person goes now (see [`Guide`]), `0..=lead_m`.
    pub fn lead_now_m(&self) -> f64 {
        self.lead_now_m
    }

    /// How much harder than comfortable the person pulls, `0..=1` (see [`Guide`]).
    pub fn effort(&self) -> f64 {
        self.effort
    }

    /// How far the person has come along the path, `0..=1`.
    pub fn progress(&self) -> f64 {
        self.s_person_m / self.path.length_m()
    }

    /// How far the robot's projection has come along the path, `0..=1`.
    pub fn robot_progress(&self) -> f64 {
        self.s_robot_m / self.path.length_m()
    }

    /// The person is at the end of the path and the robot's centre within
    /// `finish_radius_m` of it.
    pub fn finished(&self) -> bool {
        self.started
            && self.s_person_m >= self.path.length_m() - 1e-9
            && (self.robot_xy - self.path.end()).norm() <= self.params.finish_radius_m
    }

    /// Where the person's body stands in the world: 0.35 m ahead of the
    /// middle of their held hands' targets, along their heading.
    pub fn position_m(&self) -> Point2<f64> {
        let held: Vec<Vector2<f64>> = (0..2)
            .filter(|&i| self.hold.holds(i))
            .map(|i| self.offsets_base[i])
            .collect();
        let mid = held.iter().sum::<Vector2<f64>>() / held.len().max(1) as f64;
        self.lead_pose()
            .world_from_body(Point2::new(mid.x + BODY_AHEAD_OF_HANDS_M, mid.y))
    }

    /// The pose where the person wants the robot's centre now (before the reaction delay).
    pub fn lead_pose(&self) -> Pose2 {
        if let Some(turn) = &self.three_point {
            return turn.lead;
        }
        let p = self.path.point_at(self.s_person_m) + self.lead_offset_m;
        Pose2::new(p.x, p.y, self.heading_rad)
    }

    /// Where the hands that acted in the last step were (world), `None` when not held.
    pub fn hands_world_m(&self) -> [Option<Vector3<f64>>; 2] {
        self.hands
    }

    /// The forces returned by the last step.
    pub fn forces(&self) -> [Option<Vector3<f64>>; 2] {
        self.forces
    }

    /// Largest force magnitude applied on one gripper so far.
    pub fn peak_force_n(&self) -> f64 {
        self.peak_force_n
    }

    /// Steps whose inputs were not finite.
    pub fn rejected_inputs(&self) -> u64 {
        self.rejected_inputs
    }

    /// The grip.
    pub fn hold(&self) -> Hold {
        self.hold
    }

    /// The parameters.
    pub fn params(&self) -> &GuideParams {
        &self.params
    }

    /// The path.
    pub fn path(&self) -> &PathTrack {
        &self.path
    }
}

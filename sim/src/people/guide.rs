//! A person who guides the robot along a path by pulling on one or both grippers.

use std::collections::VecDeque;

use handguide_control::steering::Pose2;
use nalgebra::{Point2, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::path::PathTrack;
use super::{PeopleError, finite_in, wrap_angle};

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
        }
    }
}

impl GuideParams {
    /// Fastest walking speed accepted.
    pub const MAX_WALKING_SPEED_MPS: f64 = 1.0;

    /// One simulated participant: every behavioural parameter drawn uniformly around the
    /// default (walking speed 0.5–0.9 m/s, force limit 30–50 N, stiffness 200–400 N/m,
    /// damping 20–40 N·s/m, reaction delay 0.12–0.28 s, lead 0.17–0.33 m, comfortable pull
    /// 6–14 N, effort time 1–3 s, wall margin 0.05–0.11 m; no careful pace). Same seed, same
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
        Ok(())
    }
}

/// Time constant with which the person's pace follows how near a wall the robot is.
const CAREFUL_PACE_TIME_CONSTANT_S: f64 = 0.5;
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
    last_hands_xy: Option<[Point2<f64>; 2]>,
    intents: VecDeque<Intent>,
    hands: [Option<Vector3<f64>>; 2],
    forces: [Option<Vector3<f64>>; 2],
    peak_force_n: f64,
    rejected_inputs: u64,
    seen_wall: Option<SeenWall>,
    careful: f64,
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
            path,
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
            last_hands_xy: None,
            intents: VecDeque::new(),
            hands: [None; 2],
            forces: [None; 2],
            peak_force_n: 0.0,
            rejected_inputs: 0,
            seen_wall: None,
            careful: 1.0,
        })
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
                    s - PROJECTION_WINDOW_M.0,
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
        if dt_s > 0.0 {
            self.careful +=
                (careful - self.careful) * (dt_s / CAREFUL_PACE_TIME_CONSTANT_S).min(1.0);
        }
        let speed = self.segment_speed[self.path.segment_index(self.s_person_m)] * self.careful;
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
        let goal = (s_ref + self.lead_now_m).min(self.path.length_m());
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
        self.s_person_m += self.walk_mps * dt_s;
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
                self.s_person_m - self.params.lead_m - PROJECTION_WINDOW_M.0,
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
        let p = self.path.point_at(self.s_person_m);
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

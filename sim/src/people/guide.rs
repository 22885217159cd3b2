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
    /// How far ahead of the robot's projection on the path the person's lead frame (and with
    /// it their hands and body) goes: the person waits for the robot beyond that.
    pub lead_m: f64,
    /// The run is over once the person is at the end and the robot's centre within this.
    pub finish_radius_m: f64,
    /// Relative variation of the walking speed from one path segment to the next (seeded).
    pub speed_jitter: f64,
    /// Fastest the person turns their lead frame (and so their hands) to the path heading.
    pub turn_rate_radps: f64,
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
            finish_radius_m: 0.3,
            speed_jitter: 0.15,
            turn_rate_radps: 1.2,
        }
    }
}

impl GuideParams {
    /// Fastest walking speed accepted.
    pub const MAX_WALKING_SPEED_MPS: f64 = 1.0;

    /// One simulated participant: every behavioural parameter drawn uniformly around the
    /// default (walking speed 0.5–0.9 m/s, force limit 30–50 N, stiffness 200–400 N/m,
    /// damping 20–40 N·s/m, reaction delay 0.12–0.28 s, lead 0.17–0.33 m). Same seed, same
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
        Ok(())
    }
}

/// Half-length of the chord whose direction the person takes as the path heading.
const HEADING_CHORD_HALF_M: f64 = 0.3;
/// How far back and ahead of its last projection the robot is looked for on the path.
const PROJECTION_WINDOW_M: (f64, f64) = (0.3, 0.8);
/// Where the person's body stands: this far ahead of their hands.
const BODY_AHEAD_OF_HANDS_M: f64 = 0.35;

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
/// 2. The person's lead point `s_p` moves at walking speed towards `s_robot + lead_m` (never
///    further, so they wait for a robot that does not follow; they step back with one that
///    backs off), and their lead heading turns (rate-limited) to the path's heading there.
///    `s_robot` here is the further of the centre's projection and the held grippers'
///    (see `held_progress_m`): with one hand, the person walks on while the robot's hand
///    follows, even if its centre lags.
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
    s_robot_m: f64,
    heading_rad: f64,
    robot_xy: Point2<f64>,
    offsets_base: [Vector2<f64>; 2],
    last_hands_xy: Option<[Point2<f64>; 2]>,
    intents: VecDeque<Intent>,
    hands: [Option<Vector3<f64>>; 2],
    forces: [Option<Vector3<f64>>; 2],
    peak_force_n: f64,
    rejected_inputs: u64,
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
            s_robot_m: 0.0,
            heading_rad,
            robot_xy: start,
            offsets_base: [Vector2::zeros(); 2],
            last_hands_xy: None,
            intents: VecDeque::new(),
            hands: [None; 2],
            forces: [None; 2],
            peak_force_n: 0.0,
            rejected_inputs: 0,
        })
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
        if !self.started {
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

        // 2. The person walks, but no further than lead_m ahead of the robot, judged by its
        //    centre or by the grippers in their hands, whichever has come further.
        let s_held = self.held_progress_m(&grippers_world_m);
        let speed = self.segment_speed[self.path.segment_index(self.s_person_m)];
        let goal = (self.s_robot_m.max(s_held) + p.lead_m).min(self.path.length_m());
        self.s_person_m += (goal - self.s_person_m).clamp(-speed * dt_s, speed * dt_s);
        let want = self
            .path
            .chord_heading(self.s_person_m, HEADING_CHORD_HALF_M);
        let turn = p.turn_rate_radps * dt_s;
        self.heading_rad =
            wrap_angle(self.heading_rad + wrap_angle(want - self.heading_rad).clamp(-turn, turn));

        // 3. Hand targets at the lead pose.
        let lead = self.lead_pose();
        let hands_xy: [Point2<f64>; 2] =
            std::array::from_fn(|i| lead.world_from_body(Point2::from(self.offsets_base[i])));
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
            let gv = grippers_vel_world_mps[i];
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

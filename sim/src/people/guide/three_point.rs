//! The three-point turn: what a person does at a hairpin with a robot they cannot (or were
//! not shown how to) turn on the spot. The paper's participants did it in the doorway
//! (Fig. 6(b): "making the robot move forward and backward").

use handguide_control::steering::Pose2;
use nalgebra::{Point2, Rotation2, Vector2, Vector3};

use super::{
    Guide, HAIRPIN_WINDOW_M, Hairpin, Hold, arm_grip, grip_on_robot, robot_rates, wrap_angle,
};

/// The most the person twists their hands' frame about the robot's centre, towards the turn
/// (less once the robot is nearer the heading they want than this): an assumption.
pub(super) const THREE_POINT_TWIST_RAD: f64 = 0.3;
/// The twist they start with, and correct by feel towards the robot turning at
/// [`THREE_POINT_TURN_RATE_RADPS`] while it moves: assumptions.
pub(super) const THREE_POINT_TWIST_START_RAD: f64 = 0.1;
pub(super) const THREE_POINT_TURN_RATE_RADPS: f64 = 0.5;
/// The pull (or push) the person settles on in a three-point turn, as a fraction of their
/// comfortable pull: they manoeuvre slowly (an assumption).
pub(super) const THREE_POINT_PULL_FRACTION: f64 = 0.5;
/// The time a change of direction takes the hands (from pulling to pushing or back),
/// passing through holding still.
pub(super) const THREE_POINT_SWITCH_S: f64 = 0.6;
/// Having changed direction, the person drives the robot at least this long before they
/// look for a wall on the way again.
pub(super) const THREE_POINT_LEG_MIN_S: f64 = 1.0;
/// A wall is on the way when the direction from the robot's nearest point to it is within
/// this of the direction the robot drives in.
pub(super) const THREE_POINT_AHEAD_RAD: f64 = 1.05;
/// The person changes direction once the robot, driving at a wall, is closer to it than
/// their wall margin plus what it covers in their reaction delay and this long (it takes
/// the robot about a second to stop and steer its wheels round for the other way): an
/// assumption.
pub(super) const THREE_POINT_LOOK_AHEAD_S: f64 = 1.0;
/// The robot not moving (its centre slower than [`THREE_POINT_STUCK_MPS`]) for this long
/// into a leg, the person tries the other way.
pub(super) const THREE_POINT_STUCK_S: f64 = 2.0;
pub(super) const THREE_POINT_STUCK_MPS: f64 = 0.02;
/// Backing, the person pulls forward again once the robot has backed this far in the leg
/// (they back it to make room, not further) or turned the wrong way by
/// [`THREE_POINT_BACK_WRONG_WAY_RAD`] (backing makes it worse): assumptions. Without either, a
/// robot backed one-handed in an open room backed across it.
pub(super) const THREE_POINT_BACK_M: f64 = 0.6;
pub(super) const THREE_POINT_BACK_WRONG_WAY_RAD: f64 = 0.2;
/// The robot faces the way on within this (plus what it turns in the reaction delay): the
/// person walks on, the walk's own turning does the rest.
pub(super) const THREE_POINT_DONE_RAD: f64 = 0.3;
/// More changes of direction than this, or longer than `THREE_POINT_GIVE_UP_S`, and the
/// person gives up and walks on.
pub(super) const THREE_POINT_MAX_LEGS: u32 = 9;
pub(super) const THREE_POINT_GIVE_UP_S: f64 = 60.0;

/// A three-point turn in progress (see [`Guide`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct ThreePoint {
    pub(super) hairpin: Hairpin,
    target_yaw_rad: f64,
    t0_s: f64,
    /// +1: this leg drives the robot forward; −1: backward.
    dir: f64,
    /// Where the hands are between pulling (+1) and pushing (−1), moving to `dir` over
    /// [`THREE_POINT_SWITCH_S`].
    dir_now: f64,
    /// How far from the grippers' rest positions, along the way the robot should go, the
    /// hands pull or push: corrected by feel towards the pull they want, like the walking
    /// lead (negative: they hold back against what the twist pulls; reset at each change of
    /// direction).
    reach_m: f64,
    /// How far the hands' frame is twisted towards the turn, rad (see
    /// [`THREE_POINT_TURN_RATE_RADPS`]).
    twist_rad: f64,
    /// Changes of direction so far.
    legs: u32,
    leg_t0_s: f64,
    /// When the person will change direction (they decided a reaction delay before).
    switch_at_s: Option<f64>,
    /// How long the robot has not moved in this leg, s.
    stuck_s: f64,
    /// The robot's pose when the leg began.
    leg_from: Pose2,
    /// The robot's pose at the last step, for its rates.
    last: Option<(f64, Pose2)>,
    /// Where the hands' frame was at the last step (world): the person's lead pose.
    pub(super) lead: Pose2,
}

impl ThreePoint {
    /// What is left of the turn from `yaw_rad`: the way the path turns (a U-turn is turned
    /// the way it is drawn, even once the robot has drifted past its heading the other way;
    /// taking the shorter way there turned a robot the wrong way round, into the wall),
    /// unless the robot has overshot by less than a quarter turn.
    fn left_rad(&self, yaw_rad: f64) -> f64 {
        let left = wrap_angle(self.target_yaw_rad - yaw_rad);
        let way = self.hairpin.turn_rad.signum();
        if left * way < -std::f64::consts::FRAC_PI_2 {
            left + way * std::f64::consts::TAU
        } else {
            left
        }
    }
}

impl Guide {
    /// Where the person stops to start the manoeuvre at a hairpin: at its apex for the spin
    /// gesture, where the hairpin's window begins (half a window before the apex) for a
    /// three-point turn, which needs the room ahead.
    pub(super) fn turning_spot_m(&self, hairpin: &Hairpin) -> f64 {
        if self.params.three_point_above_rad > 0.0 {
            (hairpin.apex_m - 0.5 * HAIRPIN_WINDOW_M).max(self.s_floor_m)
        } else {
            hairpin.apex_m
        }
    }

    /// The robot has come to rest at the start of a hairpin: the person starts a
    /// three-point turn towards the path's heading after it, forward first.
    pub(super) fn start_three_point(&mut self, t_s: f64, pose: &Pose2, hairpin: Hairpin) {
        let target_yaw_rad = self
            .path
            .chord_heading(hairpin.exit_m, super::HEADING_CHORD_HALF_M);
        self.three_point = Some(ThreePoint {
            hairpin,
            target_yaw_rad,
            t0_s: t_s,
            dir: 1.0,
            dir_now: 0.0,
            reach_m: (THREE_POINT_PULL_FRACTION * self.params.comfortable_pull_n
                / self.params.spring_n_per_m)
                .min(self.params.lead_m),
            twist_rad: THREE_POINT_TWIST_START_RAD,
            legs: 0,
            leg_t0_s: t_s,
            switch_at_s: None,
            stuck_s: 0.0,
            leg_from: *pose,
            last: None,
            lead: *pose,
        });
    }

    /// One step of the three-point turn: the held grippers' forces, or `None` once the
    /// robot faces the way on (or the person gives up) and they walk on (this step then goes
    /// on as a walking one).
    pub(super) fn three_point_step(
        &mut self,
        t_s: f64,
        dt_s: f64,
        pose: &Pose2,
        grippers_world_m: &[Vector3<f64>; 2],
        grippers_vel_world_mps: &[Vector3<f64>; 2],
    ) -> Option<[Option<Vector3<f64>>; 2]> {
        let p = self.params;
        let mut turn = self.three_point?;
        let (yaw_rate, centre_vel) = robot_rates(turn.last, t_s, pose);
        turn.last = Some((t_s, *pose));
        let left = turn.left_rad(pose.yaw_rad);
        let facing = left.abs() < THREE_POINT_DONE_RAD + yaw_rate.abs() * p.reaction_delay_s;
        if facing || t_s - turn.t0_s > THREE_POINT_GIVE_UP_S || turn.legs > THREE_POINT_MAX_LEGS {
            self.three_point = None;
            self.three_point_turns += 1;
            self.three_point_legs += turn.legs + 1;
            let hairpin = turn.hairpin;
            // Given up with the robot facing no way on, they walk it round the turn as drawn,
            // from where they began.
            let from_m = self.turning_spot_m(&hairpin);
            self.walk_on(t_s, pose, hairpin, grippers_world_m, from_m);
            return None;
        }
        // A wall on the way, nearer than the margin plus what the robot covers before the
        // person acts: they will change direction a reaction delay from now.
        if turn.switch_at_s.is_none()
            && t_s - turn.leg_t0_s >= THREE_POINT_LEG_MIN_S
            && let Some(w) = self.seen_wall
        {
            let (sn, cs) = pose.yaw_rad.sin_cos();
            let travel = Vector2::new(cs, sn) * turn.dir;
            // Touching (the robot's point and the wall's coincide), the wall is where the
            // robot touches it, seen from its centre.
            let gap = w.wall - w.robot;
            let to_wall = if gap.norm() > 1e-9 {
                gap
            } else {
                w.robot - pose.position()
            };
            let n = to_wall.norm();
            let on_the_way = n > 1e-9 && to_wall.dot(&travel) / n > THREE_POINT_AHEAD_RAD.cos();
            let near = w.distance_m
                < p.wall_margin_m
                    + centre_vel.norm() * (p.reaction_delay_s + THREE_POINT_LOOK_AHEAD_S);
            if on_the_way && near {
                turn.switch_at_s = Some(t_s + p.reaction_delay_s);
            }
        }
        // Backed far enough to make room, or the wrong way round, they pull forward again.
        if turn.switch_at_s.is_none() && turn.dir < 0.0 {
            let backed_m = (pose.position() - turn.leg_from.position()).norm();
            let turned = wrap_angle(pose.yaw_rad - turn.leg_from.yaw_rad) * left.signum();
            if backed_m > THREE_POINT_BACK_M || turned < -THREE_POINT_BACK_WRONG_WAY_RAD {
                turn.switch_at_s = Some(t_s + p.reaction_delay_s);
            }
        }
        // A robot that does not go the way they push, they try the other way.
        turn.stuck_s = if centre_vel.norm() < THREE_POINT_STUCK_MPS {
            turn.stuck_s + dt_s
        } else {
            0.0
        };
        if turn.switch_at_s.is_none()
            && t_s - turn.leg_t0_s >= THREE_POINT_LEG_MIN_S
            && turn.stuck_s > THREE_POINT_STUCK_S
        {
            turn.switch_at_s = Some(t_s + p.reaction_delay_s);
        }
        if let Some(at) = turn.switch_at_s
            && t_s >= at
        {
            turn.dir = -turn.dir;
            turn.reach_m = THREE_POINT_PULL_FRACTION * p.comfortable_pull_n / p.spring_n_per_m;
            turn.legs += 1;
            turn.leg_t0_s = t_s;
            turn.switch_at_s = None;
            turn.stuck_s = 0.0;
            turn.leg_from = *pose;
        }
        let step = if dt_s > 0.0 {
            2.0 * dt_s / THREE_POINT_SWITCH_S
        } else {
            0.0
        };
        turn.dir_now += (turn.dir - turn.dir_now).clamp(-step, step);
        // By feel: the pull (or push) along the way the robot goes, the mean over the held
        // hands (the twist's couple, one hand forward and the other back, does not drive
        // it), towards the one they want, once the hands have changed direction.
        if (turn.dir_now - turn.dir).abs() < 1e-12 && dt_s > 0.0 {
            let (sn, cs) = pose.yaw_rad.sin_cos();
            let way = Vector2::new(cs, sn) * turn.dir;
            let (sum, n) = self
                .forces
                .iter()
                .flatten()
                .fold((0.0, 0u32), |(sum, n), f| (sum + way.dot(&f.xy()), n + 1));
            let felt_n = (sum / f64::from(n.max(1))).max(-p.max_force_n);
            turn.reach_m = (turn.reach_m
                + (THREE_POINT_PULL_FRACTION * p.comfortable_pull_n - felt_n) / p.spring_n_per_m
                    * (dt_s / p.pull_adjust_time_s))
                .clamp(-p.lead_m, p.lead_m);
            // And the twist, towards the turn rate they want, while the robot moves.
            if centre_vel.norm() > THREE_POINT_STUCK_MPS {
                let rate = yaw_rate * left.signum();
                turn.twist_rad = (turn.twist_rad
                    + (THREE_POINT_TURN_RATE_RADPS - rate) / THREE_POINT_TURN_RATE_RADPS
                        * THREE_POINT_TWIST_RAD
                        * (dt_s / p.pull_adjust_time_s))
                    .clamp(0.0, THREE_POINT_TWIST_RAD);
            }
        }
        // The hands' frame: on the robot, moved along its heading by the reach and twisted
        // towards the turn, off a wall the robot is closer to than the margin (by half the
        // shortfall, as when walking).
        // With one hand they twist only while pulling: pushed back and sideways at once, the
        // compliant arm turns the sideways push into a forward pull (its pan swings the
        // gripper round the shoulder) and the robot does not back.
        let both = self.hold == Hold::Both;
        let twist = if both || turn.dir > 0.0 {
            left.signum() * left.abs().min(turn.twist_rad)
        } else {
            0.0
        };
        let away_b = match self.seen_wall {
            Some(w) if w.distance_m < p.wall_margin_m => {
                let d = w.robot - w.wall;
                let n = d.norm();
                if n > 1e-9 {
                    let d_w = d
                        * (super::WALL_SHIFT_PER_SHORTFALL * (p.wall_margin_m - w.distance_m) / n);
                    Rotation2::new(-pose.yaw_rad) * d_w
                } else {
                    Vector2::zeros()
                }
            }
            _ => Vector2::zeros(),
        };
        let shift_b = Vector2::new(turn.dir_now * turn.reach_m, 0.0) + away_b;
        let lead_xy = pose.world_from_body(Point2::from(shift_b));
        turn.lead = Pose2::new(lead_xy.x, lead_xy.y, wrap_angle(pose.yaw_rad + twist));
        self.three_point = Some(turn);
        // The hand holds its gripper through a grip as stiff and damped as the person's arm,
        // moving with the robot, at the height it rests at (pushed with the height left free,
        // as when walking, the arm's free tilt swings onto its stop and the arm is not
        // read).
        let grip = arm_grip(&p);
        // The twist: holding both grippers, the person turns their hands' frame about the
        // robot's centre (one hand forward, the other back, both towards the turn); holding
        // one, they push it sideways towards the turn by as much (turning the whole frame
        // would pull or push it along the robot too, and hold it against the way the
        // robot should go).
        let rot = Rotation2::new(twist);
        for i in 0..2 {
            if !self.hold.holds(i) {
                self.hands[i] = None;
                self.forces[i] = None;
                continue;
            }
            let g = grippers_world_m[i];
            let o = self.offsets_base[i];
            let twisted = if both {
                rot * o
            } else {
                o + Vector2::new(0.0, twist.sin() * o.x)
            };
            let target = twisted + shift_b;
            let held_b = Vector3::new(target.x, target.y, self.rest_z_m[i]);
            let f = grip_on_robot(
                pose,
                (centre_vel, yaw_rate),
                (g, grippers_vel_world_mps[i]),
                &held_b,
                &grip,
                p.max_force_n,
            );
            let held_w = pose.world_from_body(Point2::from(target));
            self.peak_force_n = self.peak_force_n.max(f.norm());
            self.hands[i] = Some(Vector3::new(held_w.x, held_w.y, held_b.z));
            self.forces[i] = Some(f);
        }
        Some(self.forces)
    }

    /// Whether the person is doing a three-point turn now.
    pub fn turning_three_point(&self) -> bool {
        self.three_point.is_some()
    }

    /// How many three-point turns the person has done, and in how many legs (moves in one
    /// direction) in all.
    pub fn three_point_turns(&self) -> (u32, u32) {
        (self.three_point_turns, self.three_point_legs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn turn(turn_rad: f64, target_yaw_rad: f64) -> ThreePoint {
        ThreePoint {
            hairpin: Hairpin {
                apex_m: 1.0,
                exit_m: 1.75,
                turn_rad,
            },
            target_yaw_rad,
            t0_s: 0.0,
            dir: 1.0,
            dir_now: 0.0,
            reach_m: 0.0,
            twist_rad: 0.0,
            legs: 0,
            leg_t0_s: 0.0,
            switch_at_s: None,
            stuck_s: 0.0,
            leg_from: Pose2::ORIGIN,
            last: None,
            lead: Pose2::ORIGIN,
        }
    }

    /// A left U-turn (the path turns by +π to a heading of 3.1 rad) is turned left whatever
    /// the robot's heading, even from −0.34 rad, where the shorter way is to the right
    /// (−2.84 rad); a robot that has overshot by a little is turned back; a right U-turn the
    /// other way.
    #[test]
    fn a_three_point_turn_turns_the_way_the_path_does() {
        use std::f64::consts::TAU;
        let left = turn(std::f64::consts::PI, 3.1);
        assert!((left.left_rad(-0.34) - (3.1 + 0.34)).abs() < 1e-12);
        assert!((left.left_rad(0.0) - 3.1).abs() < 1e-12);
        assert!((left.left_rad(3.3) - (-0.2)).abs() < 1e-12);
        let right = turn(-std::f64::consts::PI, -3.1);
        assert!((right.left_rad(0.34) - (-3.1 - 0.34)).abs() < 1e-12);
        assert!((right.left_rad(-3.3) - 0.2).abs() < 1e-12);
        // The shorter way agrees with the path's: nothing changes.
        assert!((left.left_rad(2.0) - 1.1).abs() < 1e-12);
        assert!((right.left_rad(-2.0) - (-1.1)).abs() < 1e-12);
        assert!(left.left_rad(-0.34) < TAU);
    }
}

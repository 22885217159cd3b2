//! Odometry from wheel feedback: least-squares body twist and exact arc integration.

use super::geometry::{SteeringGeometry, WHEEL_COUNT, WheelGeometry};
use crate::guidance::Twist2;
use nalgebra::{Point2, Vector2};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// What one wheel module reports.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct WheelFeedback {
    /// Measured steer angle.
    pub steer_rad: f64,
    /// Measured drive speed at the contact point along `t(steer)` (`ω_wheel · radius`).
    pub drive_mps: f64,
    /// Measured steering speed (0 if unknown); the contact point swings by `d ṡ` with it.
    pub steer_rate_radps: f64,
}

impl WheelFeedback {
    /// Feedback with no steering motion.
    pub const fn new(steer_rad: f64, drive_mps: f64) -> Self {
        WheelFeedback {
            steer_rad,
            drive_mps,
            steer_rate_radps: 0.0,
        }
    }

    fn is_finite(&self) -> bool {
        self.steer_rad.is_finite()
            && self.drive_mps.is_finite()
            && self.steer_rate_radps.is_finite()
    }
}

/// The body twist that best explains the wheels, and how well it does.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TwistEstimate {
    /// Least-squares body twist in `{B}`.
    pub twist: Twist2,
    /// Per wheel: `|v + θ̇ ẑ × r_c − w|`, the contact velocity the twist cannot explain.
    pub residual_mps: [f64; WHEEL_COUNT],
    /// Root mean square of `residual_mps`.
    pub residual_rms_mps: f64,
}

/// Least-squares body twist from the four wheels' contact velocities
/// `w_i = (u_i + d ṡ_i) t(s_i)`, each of which should equal `v + θ̇ ẑ × r_c,i`:
/// `θ̇ = Σ δc_i × δw_i / Σ |δc_i|²`, `v = w̄ − θ̇ ẑ × c̄` (centroid form). `None` if any
/// feedback value is non-finite. The geometry's validation guarantees distinct contact points.
pub fn twist_from_wheels(
    geometry: &SteeringGeometry,
    feedback: &[WheelFeedback; WHEEL_COUNT],
) -> Option<TwistEstimate> {
    if !feedback.iter().all(WheelFeedback::is_finite) {
        return None;
    }
    let wheels = geometry.wheels();
    let c: [Vector2<f64>; WHEEL_COUNT] =
        std::array::from_fn(|i| wheels[i].contact_point_in_base_m(feedback[i].steer_rad));
    let w: [Vector2<f64>; WHEEL_COUNT] = std::array::from_fn(|i| {
        let f = &feedback[i];
        WheelGeometry::rolling_direction(f.steer_rad)
            * (f.drive_mps + wheels[i].contact_offset_m * f.steer_rate_radps)
    });
    let n = WHEEL_COUNT as f64;
    let c_mean = c.iter().sum::<Vector2<f64>>() / n;
    let w_mean = w.iter().sum::<Vector2<f64>>() / n;
    let (mut num, mut den) = (0.0, 0.0);
    for (ci, wi) in c.iter().zip(&w) {
        let (dc, dw) = (ci - c_mean, wi - w_mean);
        num += dc.x * dw.y - dc.y * dw.x;
        den += dc.norm_squared();
    }
    if den <= 0.0 {
        return None;
    }
    let yaw = num / den;
    let v = w_mean - Vector2::new(-c_mean.y, c_mean.x) * yaw;
    let twist = Twist2::new(v.x, v.y, yaw);
    let residual_mps: [f64; WHEEL_COUNT] = std::array::from_fn(|i| {
        let predicted = v + Vector2::new(-c[i].y, c[i].x) * yaw;
        (predicted - w[i]).norm()
    });
    let residual_rms_mps = (residual_mps.iter().map(|r| r * r).sum::<f64>() / n).sqrt();
    Some(TwistEstimate {
        twist,
        residual_mps,
        residual_rms_mps,
    })
}

/// A planar pose: here, of `{B}` in the odometry frame `{O}`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pose2 {
    /// Position x in the parent frame.
    pub x_m: f64,
    /// Position y in the parent frame.
    pub y_m: f64,
    /// Heading, wrapped to `(−π, π]`.
    pub yaw_rad: f64,
}

impl Pose2 {
    /// The origin.
    pub const ORIGIN: Pose2 = Pose2 {
        x_m: 0.0,
        y_m: 0.0,
        yaw_rad: 0.0,
    };

    /// A pose from its three coordinates.
    pub const fn new(x_m: f64, y_m: f64, yaw_rad: f64) -> Self {
        Pose2 { x_m, y_m, yaw_rad }
    }

    /// The position as a point.
    pub fn position(&self) -> Point2<f64> {
        Point2::new(self.x_m, self.y_m)
    }

    /// Maps a point given in the body frame to the parent frame (`parent_from_body`).
    pub fn world_from_body(&self, body: Point2<f64>) -> Point2<f64> {
        let (s, c) = self.yaw_rad.sin_cos();
        Point2::new(
            self.x_m + c * body.x - s * body.y,
            self.y_m + s * body.x + c * body.y,
        )
    }

    /// Maps a parent-frame point into the body frame (`body_from_world`).
    pub fn body_from_world(&self, world: Point2<f64>) -> Point2<f64> {
        let (s, c) = self.yaw_rad.sin_cos();
        let (dx, dy) = (world.x - self.x_m, world.y - self.y_m);
        Point2::new(c * dx + s * dy, -s * dx + c * dy)
    }

    /// The pose after moving with the body twist `twist` (constant in `{B}`) for `dt_s`: the
    /// exact arc. With `a = θ̇ dt`, the displacement in the starting body frame is
    /// `[sin a, −(1 − cos a); 1 − cos a, sin a] / θ̇ · (ẋ, ẏ)` (series for small `a`).
    pub fn integrate(&self, twist: &Twist2, dt_s: f64) -> Pose2 {
        let a = twist.yaw_radps * dt_s;
        let (s_term, c_term) = if a.abs() < 1e-6 {
            (
                dt_s * (1.0 - a * a / 6.0),
                dt_s * 0.5 * a * (1.0 - a * a / 12.0),
            )
        } else {
            (a.sin() / twist.yaw_radps, (1.0 - a.cos()) / twist.yaw_radps)
        };
        let dx = s_term * twist.x_mps - c_term * twist.y_mps;
        let dy = c_term * twist.x_mps + s_term * twist.y_mps;
        let (sin, cos) = self.yaw_rad.sin_cos();
        Pose2 {
            x_m: self.x_m + cos * dx - sin * dy,
            y_m: self.y_m + sin * dx + cos * dy,
            yaw_rad: wrap_angle(self.yaw_rad + a),
        }
    }
}

/// `angle` wrapped to `(−π, π]`.
fn wrap_angle(angle: f64) -> f64 {
    let w = (angle + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI { w + 2.0 * PI } else { w }
}

/// One odometry update.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OdometryUpdate {
    /// The twist estimate used.
    pub estimate: TwistEstimate,
    /// Some wheel's residual exceeded the slip threshold.
    pub slip: bool,
    /// The pose after the update.
    pub odom_from_base: Pose2,
}

/// Wheel odometry: the pose of `{B}` in `{O}`, integrated from wheel feedback.
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry {
    odom_from_base: Pose2,
    slip_residual_mps: f64,
}

impl Odometry {
    /// Odometry starting at `odom_from_base`; a wheel residual above `slip_residual_mps`
    /// (non-finite or negative: never) flags slip.
    pub fn new(odom_from_base: Pose2, slip_residual_mps: f64) -> Self {
        Odometry {
            odom_from_base,
            slip_residual_mps: if slip_residual_mps >= 0.0 {
                slip_residual_mps
            } else {
                f64::INFINITY
            },
        }
    }

    /// The current pose.
    pub fn odom_from_base(&self) -> Pose2 {
        self.odom_from_base
    }

    /// Resets the pose.
    pub fn reset(&mut self, odom_from_base: Pose2) {
        self.odom_from_base = odom_from_base;
    }

    /// Estimates the twist from `feedback` and integrates it over `dt_s` (held constant over
    /// the step). `None`, and no change, for non-finite feedback or a `dt_s` that is not
    /// finite and non-negative.
    pub fn update(
        &mut self,
        geometry: &SteeringGeometry,
        feedback: &[WheelFeedback; WHEEL_COUNT],
        dt_s: f64,
    ) -> Option<OdometryUpdate> {
        if !(dt_s.is_finite() && dt_s >= 0.0) {
            return None;
        }
        let estimate = twist_from_wheels(geometry, feedback)?;
        let next = self.odom_from_base.integrate(&estimate.twist, dt_s);
        if !(next.x_m.is_finite() && next.y_m.is_finite() && next.yaw_rad.is_finite()) {
            return None;
        }
        self.odom_from_base = next;
        Some(OdometryUpdate {
            estimate,
            slip: estimate
                .residual_mps
                .iter()
                .any(|r| *r > self.slip_residual_mps),
            odom_from_base: next,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::steering::{SteerBranchPolicy, SteeringConfig, SteeringController, wheel_targets};
    use handguide_protocol::robot::RobotDescription;
    use proptest::prelude::*;

    fn geometry() -> SteeringGeometry {
        SteeringGeometry::from_description(&RobotDescription::irl1().base).unwrap()
    }

    fn feedback_for(g: &SteeringGeometry, t: &Twist2) -> [WheelFeedback; 4] {
        let policy = SteerBranchPolicy::default();
        wheel_targets(g, t, &[0.0; 4], &[0.0; 4], policy)
            .map(|w| WheelFeedback::new(w.steer_rad, w.drive_mps))
    }

    proptest! {
        #[test]
        fn setpoints_round_trip_to_the_commanded_twist(
            x in -0.45..0.45f64, y in -0.45..0.45f64, w in -0.5..0.5f64,
        ) {
            let g = geometry();
            let t = Twist2::new(x, y, w);
            let e = twist_from_wheels(&g, &feedback_for(&g, &t)).unwrap();
            prop_assert!((e.twist.x_mps - x).abs() < 1e-12);
            prop_assert!((e.twist.y_mps - y).abs() < 1e-12);
            prop_assert!((e.twist.yaw_radps - w).abs() < 1e-12);
            prop_assert!(e.residual_rms_mps < 1e-12);
        }
    }

    #[test]
    fn steering_while_rolling_around_the_axis_is_no_motion() {
        // A wheel steering at 1 rad/s and rolling at -d ṡ keeps its contact point still.
        let g = geometry();
        let mut fb = [WheelFeedback::new(0.3, 0.0); 4];
        fb[0].steer_rate_radps = 1.0;
        fb[0].drive_mps = -g.wheels()[0].contact_offset_m;
        let e = twist_from_wheels(&g, &fb).unwrap();
        assert!(e.twist.linear_speed_mps() < 1e-15 && e.twist.yaw_radps.abs() < 1e-15);
    }

    #[test]
    fn a_slipping_wheel_stands_out_in_the_residual() {
        let g = geometry();
        let mut fb = feedback_for(&g, &Twist2::new(0.3, 0.05, 0.2));
        fb[2].drive_mps += 0.08;
        let mut odo = Odometry::new(Pose2::ORIGIN, 0.02);
        let up = odo.update(&g, &fb, 0.01).unwrap();
        assert!(up.slip);
        let worst = (0..4)
            .max_by(|a, b| up.estimate.residual_mps[*a].total_cmp(&up.estimate.residual_mps[*b]))
            .unwrap();
        assert_eq!(worst, 2);
        fb[1].drive_mps = f64::NAN;
        assert!(odo.update(&g, &fb, 0.01).is_none());
        assert_eq!(odo.odom_from_base(), up.odom_from_base);
    }

    /// Closed form: a constant twist turns about the ICR `c`, fixed in `{O}`:
    /// `p(t) = c + R(θ̇ t) (p0 − c)`, `θ(t) = θ0 + θ̇ t`.
    fn arc_ground_truth(p0: Pose2, t: &Twist2, time_s: f64) -> Pose2 {
        let (s0, c0) = p0.yaw_rad.sin_cos();
        let icr_b = Vector2::new(-t.y_mps / t.yaw_radps, t.x_mps / t.yaw_radps);
        let c = Vector2::new(
            p0.x_m + c0 * icr_b.x - s0 * icr_b.y,
            p0.y_m + s0 * icr_b.x + c0 * icr_b.y,
        );
        let r = Vector2::new(p0.x_m, p0.y_m) - c;
        let (s, co) = (t.yaw_radps * time_s).sin_cos();
        Pose2 {
            x_m: c.x + co * r.x - s * r.y,
            y_m: c.y + s * r.x + co * r.y,
            yaw_rad: wrap_angle(p0.yaw_rad + t.yaw_radps * time_s),
        }
    }

    #[test]
    fn constant_twist_integrates_into_the_exact_arc() {
        let g = geometry();
        for t in [
            Twist2::new(0.3, 0.1, 0.4),
            Twist2::new(-0.2, 0.05, -0.5),
            Twist2::new(0.0, 0.0, 0.5),
        ] {
            let p0 = Pose2 {
                x_m: 1.0,
                y_m: -2.0,
                yaw_rad: 2.5,
            };
            let fb = feedback_for(&g, &t);
            let mut odo = Odometry::new(p0, 0.01);
            for _ in 0..2000 {
                let up = odo.update(&g, &fb, 0.01).unwrap();
                assert!(!up.slip);
            }
            let want = arc_ground_truth(p0, &t, 20.0);
            let got = odo.odom_from_base();
            assert!((got.x_m - want.x_m).abs() < 1e-10, "{got:?} vs {want:?}");
            assert!((got.y_m - want.y_m).abs() < 1e-10);
            assert!(wrap_angle(got.yaw_rad - want.yaw_rad).abs() < 1e-10);
        }
        // Straight line, and the small-angle series against the closed form.
        let p = Pose2::ORIGIN.integrate(&Twist2::new(0.3, -0.1, 0.0), 2.0);
        assert!((p.x_m - 0.6).abs() < 1e-15 && (p.y_m + 0.2).abs() < 1e-15);
        let t = Twist2::new(0.3, 0.1, 1e-7);
        let p = Pose2::ORIGIN.integrate(&t, 1.0);
        let q = arc_ground_truth(Pose2::ORIGIN, &t, 1.0);
        assert!((p.x_m - q.x_m).abs() < 1e-9 && (p.y_m - q.y_m).abs() < 1e-9);
    }

    #[test]
    fn controller_setpoints_in_steady_state_give_back_the_command() {
        let g = geometry();
        let mut c = SteeringController::new(g.clone(), SteeringConfig::default()).unwrap();
        let cmd = Twist2::new(0.35, -0.1, 0.3);
        let mut out = c.step(&cmd, 0.01);
        for _ in 0..400 {
            out = c.step(&cmd, 0.01);
        }
        let fb = out.wheels.map(|w| WheelFeedback {
            steer_rad: w.steer_rad,
            drive_mps: w.drive_mps,
            steer_rate_radps: w.steer_rate_radps,
        });
        let e = twist_from_wheels(&g, &fb).unwrap();
        assert!((e.twist.x_mps - 0.35).abs() < 1e-9);
        assert!((e.twist.y_mps + 0.1).abs() < 1e-9);
        assert!((e.twist.yaw_radps - 0.3).abs() < 1e-9);
    }
}

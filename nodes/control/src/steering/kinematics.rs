//! Body twist → ICR → per-wheel steer angle and drive speed (see the module root for the
//! derivation).

use super::geometry::{SteeringGeometry, WHEEL_COUNT, WheelGeometry};
use crate::guidance::Twist2;
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Below this `|θ̇|` a twist is a pure translation: [`icr_in_base_m`] returns `None`.
pub const ICR_MIN_YAW_RADPS: f64 = 1e-9;

/// Below this steering-axis point speed the heading is undefined (the ICR is on the axis) and
/// the wheel keeps its current heading.
pub const STEER_AXIS_MIN_SPEED_MPS: f64 = 1e-12;

/// How a steer angle is chosen among the admissible `line + kπ` (at most two on a chassis
/// whose range spans less than 2π).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum SteerBranchPolicy {
    /// Flip-and-reverse where the range allows: take the candidate nearest the current heading,
    /// except that the continuation of the previous target (the candidate nearest to it) is
    /// kept unless the other candidate is nearer the current heading by more than
    /// `hysteresis_rad`. Stops a wheel whose line hovers near ±90° from its heading from
    /// chattering between two targets 180° apart.
    Continuous {
        /// Margin, in radians of steering travel, before switching branch.
        hysteresis_rad: f64,
    },
    /// Memoryless: the candidate nearest `home_rad`, whatever the current heading (the naive
    /// mapping; more reorientations, useful as a baseline).
    NearestToHome {
        /// Preferred heading.
        home_rad: f64,
    },
}

impl Default for SteerBranchPolicy {
    fn default() -> Self {
        SteerBranchPolicy::Continuous {
            hysteresis_rad: 10f64.to_radians(),
        }
    }
}

/// A wheel's kinematic target for one twist.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WheelTarget {
    /// Steer angle, inside the wheel's range.
    pub steer_rad: f64,
    /// Drive speed at the contact point along `t(steer)`: `v_s · t − θ̇ d`.
    pub drive_mps: f64,
    /// `false` when the ICR sits on the steering axis and the heading was simply kept.
    pub heading_defined: bool,
}

/// The instantaneous centre of rotation in `{B}`, `(−ẏ / θ̇, ẋ / θ̇)`; `None` for a pure
/// translation (`|θ̇| <` [`ICR_MIN_YAW_RADPS`]) or a non-finite twist.
pub fn icr_in_base_m(twist: &Twist2) -> Option<Vector2<f64>> {
    let w = twist.yaw_radps;
    if !twist.is_finite() || w.abs() < ICR_MIN_YAW_RADPS {
        return None;
    }
    Some(Vector2::new(-twist.y_mps / w, twist.x_mps / w))
}

/// Rigid-body velocity of the point `p` of the base: `v + θ̇ ẑ × p = (ẋ − θ̇ p_y, ẏ + θ̇ p_x)`.
pub fn rigid_velocity_at(twist: &Twist2, p_in_base_m: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(
        twist.x_mps - twist.yaw_radps * p_in_base_m.y,
        twist.y_mps + twist.yaw_radps * p_in_base_m.x,
    )
}

/// Drive speed that makes the wheel, steered at `steer_rad`, roll with the body:
/// the rigid velocity at its contact point projected on `t(steer)`. At the kinematic heading
/// this is exact (`v_s · t − θ̇ d`); at any other heading it is the best rolling speed.
pub fn drive_speed_mps(wheel: &WheelGeometry, twist: &Twist2, steer_rad: f64) -> f64 {
    let rc = wheel.contact_point_in_base_m(steer_rad);
    rigid_velocity_at(twist, &rc).dot(&WheelGeometry::rolling_direction(steer_rad))
}

/// The admissible steer angles for a rolling line at angle `line_rad`: `line + kπ` inside the
/// wheel's range, lowest first.
pub fn candidate_steer_angles(wheel: &WheelGeometry, line_rad: f64) -> impl Iterator<Item = f64> {
    let base = line_rad.rem_euclid(2.0 * PI);
    let (lo, hi) = (wheel.steer_min_rad, wheel.steer_max_rad);
    let k_min = ((lo - base) / PI).ceil() as i64;
    let k_max = ((hi - base) / PI).floor() as i64;
    (k_min..=k_max.min(k_min + 2))
        .map(move |k| base + k as f64 * PI)
        .filter(move |s| (lo..=hi).contains(s))
}

/// Chooses the steer angle for the rolling line `line_rad` (see [`SteerBranchPolicy`]).
/// Falls back to the range end nearest the line if rounding left no candidate.
pub fn choose_steer(
    wheel: &WheelGeometry,
    line_rad: f64,
    current_rad: f64,
    previous_target_rad: f64,
    policy: SteerBranchPolicy,
) -> f64 {
    let nearest = |r: f64| {
        candidate_steer_angles(wheel, line_rad)
            .min_by(|a, b| (a - r).abs().total_cmp(&(b - r).abs()))
    };
    let chosen = match policy {
        SteerBranchPolicy::NearestToHome { home_rad } => nearest(home_rad),
        SteerBranchPolicy::Continuous { hysteresis_rad } => {
            match (nearest(current_rad), nearest(previous_target_rad)) {
                (Some(best), Some(cont)) => {
                    if (cont - current_rad).abs() <= (best - current_rad).abs() + hysteresis_rad {
                        Some(cont)
                    } else {
                        Some(best)
                    }
                }
                (best, _) => best,
            }
        }
    };
    chosen.unwrap_or_else(|| {
        let near_line = line_rad - ((line_rad - current_rad) / PI).round() * PI;
        wheel.clamp_steer(near_line)
    })
}

/// The kinematic target of one wheel: heading parallel to `v_s`, chosen among `s + kπ`, and
/// the drive speed at that heading.
pub fn wheel_target(
    wheel: &WheelGeometry,
    twist: &Twist2,
    current_rad: f64,
    previous_target_rad: f64,
    policy: SteerBranchPolicy,
) -> WheelTarget {
    let vs = rigid_velocity_at(twist, &wheel.steer_axis_in_base_m);
    let (steer_rad, heading_defined) = if vs.norm() <= STEER_AXIS_MIN_SPEED_MPS {
        (wheel.clamp_steer(current_rad), false)
    } else {
        let line = vs.y.atan2(vs.x);
        let s = choose_steer(wheel, line, current_rad, previous_target_rad, policy);
        (s, true)
    };
    WheelTarget {
        steer_rad,
        drive_mps: drive_speed_mps(wheel, twist, steer_rad),
        heading_defined,
    }
}

/// [`wheel_target`] for the four wheels.
pub fn wheel_targets(
    geometry: &SteeringGeometry,
    twist: &Twist2,
    current_rad: &[f64; WHEEL_COUNT],
    previous_target_rad: &[f64; WHEEL_COUNT],
    policy: SteerBranchPolicy,
) -> [WheelTarget; WHEEL_COUNT] {
    let w = geometry.wheels();
    std::array::from_fn(|i| {
        wheel_target(&w[i], twist, current_rad[i], previous_target_rad[i], policy)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use handguide_protocol::robot::RobotDescription;
    use proptest::prelude::*;

    fn geometry() -> SteeringGeometry {
        SteeringGeometry::from_description(&RobotDescription::irl1().base).unwrap()
    }

    const POLICY: SteerBranchPolicy = SteerBranchPolicy::Continuous {
        hysteresis_rad: 0.17,
    };

    #[test]
    fn pure_forward_gives_zero_headings_and_equal_speeds() {
        let g = geometry();
        for start in [0.0, 1.2, -1.5, 1.8] {
            let cur = [start; 4];
            let t = wheel_targets(&g, &Twist2::new(0.3, 0.0, 0.0), &cur, &cur, POLICY);
            for w in t {
                assert!(w.steer_rad.abs() < 1e-15, "{t:?}");
                assert!((w.drive_mps - 0.3).abs() < 1e-15);
            }
        }
        // Backwards: same headings, reversed speeds.
        let t = wheel_targets(
            &g,
            &Twist2::new(-0.3, 0.0, 0.0),
            &[0.0; 4],
            &[0.0; 4],
            POLICY,
        );
        assert!(
            t.iter()
                .all(|w| w.steer_rad.abs() < 1e-15 && (w.drive_mps + 0.3).abs() < 1e-15)
        );
    }

    #[test]
    fn yaw_left_while_forward_puts_the_icr_on_the_left() {
        let t = Twist2::new(0.3, 0.0, 0.2);
        let icr = icr_in_base_m(&t).unwrap();
        assert!(icr.y > 0.0 && icr.x.abs() < 1e-15);
        assert!((icr.y - 1.5).abs() < 1e-12);
        assert_eq!(icr_in_base_m(&Twist2::new(0.3, 0.1, 0.0)), None);
        // The right (outer) wheels roll faster than the left (inner) ones.
        let g = geometry();
        let w = wheel_targets(&g, &t, &[0.0; 4], &[0.0; 4], POLICY);
        assert!(w[3].drive_mps > w[0].drive_mps && w[2].drive_mps > w[1].drive_mps);
        // Front wheels steer left (positive), rear wheels right, like a turning four-wheel steer.
        assert!(w[0].steer_rad > 0.0 && w[3].steer_rad > 0.0);
        assert!(w[1].steer_rad < 0.0 && w[2].steer_rad < 0.0);
    }

    #[test]
    fn wheel_on_the_icr_keeps_its_heading() {
        let g = geometry();
        let fl = &g.wheels()[0];
        // ICR on the front-left steering axis: v_s = 0.
        let w = 0.4;
        let icr = fl.steer_axis_in_base_m;
        let t = Twist2::new(w * icr.y, -w * icr.x, w);
        let tgt = wheel_target(fl, &t, 0.7, 0.7, POLICY);
        assert!(!tgt.heading_defined && tgt.steer_rad == 0.7);
        assert!((tgt.drive_mps + w * fl.contact_offset_m).abs() < 1e-15);
    }

    #[test]
    fn hysteresis_keeps_a_wheel_from_chattering_at_ninety_degrees() {
        let g = geometry();
        let fl = &g.wheels()[0];
        let eps = 0.2f64.to_radians();
        let up = std::f64::consts::FRAC_PI_2;
        // Current heading 0; the line wobbles around +90°. The first choice is +90 - eps.
        let s1 = choose_steer(fl, up - eps, 0.0, 0.0, POLICY);
        assert!((s1 - (up - eps)).abs() < 1e-12);
        // The line moves to 90 + eps: -90 + eps is nearer the heading by 2 eps, within the
        // hysteresis, so the target continues at +90 + eps.
        let s2 = choose_steer(fl, up + eps, 0.0, s1, POLICY);
        assert!((s2 - (up + eps)).abs() < 1e-12);
        // Without hysteresis it would flip by 180°.
        let none = SteerBranchPolicy::Continuous {
            hysteresis_rad: 0.0,
        };
        let s3 = choose_steer(fl, up + eps, 0.0, s1, none);
        assert!((s3 - (-up + eps)).abs() < 1e-12);
        // Out of range (> 105°) only the flipped angle remains.
        let s4 = choose_steer(fl, 110f64.to_radians(), 1.8, 1.8, POLICY);
        assert!((s4 - (-70f64).to_radians()).abs() < 1e-12);
    }

    #[test]
    fn flipping_moves_the_contact_point_so_speed_is_not_just_negated() {
        let g = geometry();
        let fl = &g.wheels()[0];
        let t = Twist2::new(0.2, 0.1, 0.3);
        let s = wheel_target(fl, &t, 0.0, 0.0, POLICY).steer_rad;
        let u = drive_speed_mps(fl, &t, s);
        let u_flip = drive_speed_mps(fl, &t, s - PI);
        let theta_d = t.yaw_radps * fl.contact_offset_m;
        assert!((u + u_flip + 2.0 * theta_d).abs() < 1e-15);
    }

    fn admissible_twist() -> impl Strategy<Value = Twist2> {
        (0.0..=0.45f64, -PI..PI, -0.5..=0.5f64)
            .prop_map(|(v, dir, w)| Twist2::new(v * dir.cos(), v * dir.sin(), w))
    }

    fn steer_in_range() -> impl Strategy<Value = [f64; 4]> {
        prop::array::uniform4(-1.8326..=1.8326f64)
    }

    proptest! {
        /// Ground truth computed here from the geometry alone: the contact point
        /// `r_s + d (−sin s, cos s)` and the rigid velocity `(ẋ − θ̇ y, ẏ + θ̇ x)` there.
        #[test]
        fn contact_velocity_equals_rigid_body_velocity(
            twist in admissible_twist(),
            current in steer_in_range(),
            previous in steer_in_range(),
            nearest_home in any::<bool>(),
        ) {
            let g = geometry();
            let policy = if nearest_home {
                SteerBranchPolicy::NearestToHome { home_rad: 0.0 }
            } else {
                POLICY
            };
            let targets = wheel_targets(&g, &twist, &current, &previous, policy);
            for (w, t) in g.wheels().iter().zip(targets.iter()) {
                let s = t.steer_rad;
                prop_assert!(s >= w.steer_min_rad && s <= w.steer_max_rad);
                let (sin, cos) = s.sin_cos();
                let d = w.contact_offset_m;
                let rcx = w.steer_axis_in_base_m.x - d * sin;
                let rcy = w.steer_axis_in_base_m.y + d * cos;
                let rigid = (twist.x_mps - twist.yaw_radps * rcy, twist.y_mps + twist.yaw_radps * rcx);
                let contact = (t.drive_mps * cos, t.drive_mps * sin);
                prop_assert!((contact.0 - rigid.0).abs() < 1e-9, "{t:?} {twist:?}");
                prop_assert!((contact.1 - rigid.1).abs() < 1e-9, "{t:?} {twist:?}");
            }
        }
    }
}

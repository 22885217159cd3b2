//! Pure geometry for the visualiser: the ICR of a twist, the door opening of a world, region
//! outlines. No rerun types here, so it is tested without a recording.

use handguide_control::guidance::Twist2;
use handguide_control::steering::SteeringState;
use handguide_sim::world::{Pose2, Region, Segment, World};
use nalgebra::{Point2, Vector2, Vector3};

/// Yaw rates below this (rad/s) have no ICR worth drawing (pure translation).
pub const MIN_ICR_YAW_RATE_RADPS: f64 = 1e-3;

/// The instantaneous centre of rotation of `twist` in `{B}`: `(−ẏ/θ̇, ẋ/θ̇)`, or `None` for a
/// (near) pure translation, `|θ̇| < MIN_ICR_YAW_RATE_RADPS`, or an ICR farther than
/// `max_distance_m` from the base centre.
///
/// ```
/// use handguide::viz::geometry::icr_in_base;
/// use handguide_control::guidance::Twist2;
///
/// // 1 m/s forward while turning left at 1 rad/s: the centre is 1 m to the left.
/// let icr = icr_in_base(&Twist2 { x_mps: 1.0, y_mps: 0.0, yaw_radps: 1.0 }, 10.0).unwrap();
/// assert!((icr.x - 0.0).abs() < 1e-12 && (icr.y - 1.0).abs() < 1e-12);
/// // A pure spin turns about the centre.
/// let spin = icr_in_base(&Twist2 { x_mps: 0.0, y_mps: 0.0, yaw_radps: -0.5 }, 10.0).unwrap();
/// assert!(spin.coords.norm() < 1e-12);
/// // Straight ahead: no ICR.
/// assert!(icr_in_base(&Twist2 { x_mps: 0.3, y_mps: 0.0, yaw_radps: 0.0 }, 10.0).is_none());
/// ```
pub fn icr_in_base(twist: &Twist2, max_distance_m: f64) -> Option<Point2<f64>> {
    let w = twist.yaw_radps;
    if !w.is_finite() || w.abs() < MIN_ICR_YAW_RATE_RADPS {
        return None;
    }
    let icr = Point2::new(-twist.y_mps / w, twist.x_mps / w);
    (icr.coords.norm() <= max_distance_m).then_some(icr)
}

/// A vector of `{B}` in the world frame (rotation by the base yaw; z unchanged).
pub fn world_from_base_vector(pose: &Pose2, v_b: &Vector3<f64>) -> Vector3<f64> {
    let (s, c) = pose.yaw_rad.sin_cos();
    Vector3::new(c * v_b.x - s * v_b.y, s * v_b.x + c * v_b.y, v_b.z)
}

/// A point of `{B}` in the world frame: `pose ⊕ p_b` (z unchanged).
pub fn world_from_base_point(pose: &Pose2, p_b: &Vector3<f64>) -> Vector3<f64> {
    world_from_base_vector(pose, p_b) + Vector3::new(pose.x_m, pose.y_m, 0.0)
}

/// The door opening through the world pose named `door`: the segment across the pose's
/// heading between the nearest walls on either side, found by casting rays up to
/// `max_reach_m`. `None` without a `door` pose or without a wall on both sides.
pub fn door_opening(world: &World, max_reach_m: f64) -> Option<(Point2<f64>, Point2<f64>)> {
    let pose = world.pose("door")?;
    let p = pose.position();
    let across = Vector2::new(-pose.yaw_rad.sin(), pose.yaw_rad.cos());
    let cast = |dir: Vector2<f64>| -> Option<Point2<f64>> {
        let ray = Segment {
            a: p,
            b: p + dir * max_reach_m,
        };
        world
            .walls
            .iter()
            .filter_map(|w| ray.intersection(&w.segment))
            .min_by(|a, b| (a - p).norm().total_cmp(&(b - p).norm()))
    };
    Some((cast(across)?, cast(-across)?))
}

/// Outline of a region as a closed polyline (`segments` sides for a circle).
pub fn region_outline(region: &Region, segments: usize) -> Vec<[f64; 2]> {
    match *region {
        Region::Circle { center_m, radius_m } => {
            let n = segments.max(3);
            (0..=n)
                .map(|i| {
                    let a = std::f64::consts::TAU * i as f64 / n as f64;
                    [
                        center_m[0] + radius_m * a.cos(),
                        center_m[1] + radius_m * a.sin(),
                    ]
                })
                .collect()
        }
        Region::Box { min_m, max_m } => vec![
            [min_m[0], min_m[1]],
            [max_m[0], min_m[1]],
            [max_m[0], max_m[1]],
            [min_m[0], max_m[1]],
            [min_m[0], min_m[1]],
        ],
    }
}

/// The steering state as a number for plots: 0 driving, 1 decelerating, 2 reorienting,
/// 3 stopped, 4 e-stopped.
pub fn steering_state_code(state: SteeringState) -> f64 {
    match state {
        SteeringState::Driving => 0.0,
        SteeringState::Decelerating => 1.0,
        SteeringState::Reorienting => 2.0,
        SteeringState::Stopped => 3.0,
        SteeringState::EStopped => 4.0,
    }
}

/// Lower-case name of a steering state (`driving`, `reorienting`, ...).
pub fn steering_state_name(state: SteeringState) -> &'static str {
    match state {
        SteeringState::Driving => "driving",
        SteeringState::Decelerating => "decelerating",
        SteeringState::Reorienting => "reorienting",
        SteeringState::Stopped => "stopped",
        SteeringState::EStopped => "e-stopped",
    }
}

/// `[x, y, z]` as the `f32` triple rerun takes.
pub fn f32x3(x: f64, y: f64, z: f64) -> [f32; 3] {
    [x as f32, y as f32, z as f32]
}

/// A nalgebra vector as the `f32` triple rerun takes.
pub fn v3(v: &Vector3<f64>) -> [f32; 3] {
    f32x3(v.x, v.y, v.z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn icr_of_sideways_turn_is_behind() {
        // Moving left at 0.5 m/s while turning left at 0.5 rad/s: centre 1 m behind.
        let icr = icr_in_base(
            &Twist2 {
                x_mps: 0.0,
                y_mps: 0.5,
                yaw_radps: 0.5,
            },
            10.0,
        );
        let icr = icr.expect("turning");
        assert!((icr.x + 1.0).abs() < 1e-12 && icr.y.abs() < 1e-12);
        // The ICR is where the velocity field vanishes: v + ω × r = 0.
        let v = Vector2::new(0.0 - 0.5 * icr.y, 0.5 + 0.5 * icr.x);
        assert!(v.norm() < 1e-12);
    }

    #[test]
    fn base_points_rotate_then_translate() {
        let pose = Pose2::new(1.0, 2.0, std::f64::consts::FRAC_PI_2);
        let p = world_from_base_point(&pose, &Vector3::new(0.5, 0.0, 0.3));
        assert!((p - Vector3::new(1.0, 2.5, 0.3)).norm() < 1e-12, "{p}");
    }

    #[test]
    fn far_icr_is_dropped() {
        let t = Twist2 {
            x_mps: 0.5,
            y_mps: 0.0,
            yaw_radps: 0.01,
        };
        assert!(icr_in_base(&t, 10.0).is_none());
        assert!(icr_in_base(&t, 100.0).is_some());
    }

    #[test]
    fn doorway_door_is_90_cm() {
        let world = World::doorway();
        let (a, b) = door_opening(&world, 3.0).expect("doorway has a door");
        assert!(((a - b).norm() - 0.90).abs() < 1e-9, "{a} {b}");
    }

    #[test]
    fn box_outline_is_closed() {
        let o = region_outline(
            &Region::Box {
                min_m: [0.0, 0.0],
                max_m: [1.0, 2.0],
            },
            8,
        );
        assert_eq!(o.first(), o.last());
        assert_eq!(o.len(), 5);
    }
}

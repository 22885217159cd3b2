//! The validated wheel layout of an AZIMUT-3 base.

use handguide_protocol::robot::{BaseDescription, WheelDescription};
use nalgebra::Vector2;
use std::f64::consts::PI;

/// AZIMUT-3 has four wheel modules.
pub const WHEEL_COUNT: usize = 4;

/// Minimum distance kept between two wheels' possible contact points.
const MIN_CONTACT_SEPARATION_M: f64 = 1e-3;

/// One steerable, drivable wheel with a lateral contact offset.
#[derive(Debug, Clone, PartialEq)]
pub struct WheelGeometry {
    /// Human name (`front_left`, ...).
    pub name: String,
    /// Where the steering axis meets the floor, in `{B}`.
    pub steer_axis_in_base_m: Vector2<f64>,
    /// Signed offset `d` of the contact point along the left normal `n(s) = (−sin s, cos s)`.
    pub contact_offset_m: f64,
    /// Lowest steer angle (0 = rolling along `+x` of `{B}`).
    pub steer_min_rad: f64,
    /// Highest steer angle.
    pub steer_max_rad: f64,
    /// Steering speed limit.
    pub max_steer_rate_radps: f64,
    /// Drive speed limit at the contact point.
    pub max_drive_speed_mps: f64,
    /// Drive acceleration limit at the contact point.
    pub max_drive_accel_mps2: f64,
}

impl WheelGeometry {
    /// The wheel of a robot description (not yet validated; [`SteeringGeometry::new`] does).
    pub fn from_description(w: &WheelDescription) -> Self {
        WheelGeometry {
            name: w.name.clone(),
            steer_axis_in_base_m: Vector2::new(w.steer_axis_xy_m[0], w.steer_axis_xy_m[1]),
            contact_offset_m: w.contact_offset_m,
            steer_min_rad: w.steer_min_rad,
            steer_max_rad: w.steer_max_rad,
            max_steer_rate_radps: w.max_steer_rate_radps,
            max_drive_speed_mps: w.max_drive_speed_mps,
            max_drive_accel_mps2: w.max_drive_accel_mps2,
        }
    }

    /// Rolling direction `t(s) = (cos s, sin s)`.
    pub fn rolling_direction(steer_rad: f64) -> Vector2<f64> {
        let (sin, cos) = steer_rad.sin_cos();
        Vector2::new(cos, sin)
    }

    /// Left normal `n(s) = ẑ × t(s) = (−sin s, cos s)`.
    pub fn left_normal(steer_rad: f64) -> Vector2<f64> {
        let (sin, cos) = steer_rad.sin_cos();
        Vector2::new(-sin, cos)
    }

    /// Contact point `r_c = r_s + d n(s)` in `{B}`.
    pub fn contact_point_in_base_m(&self, steer_rad: f64) -> Vector2<f64> {
        self.steer_axis_in_base_m + Self::left_normal(steer_rad) * self.contact_offset_m
    }

    /// Whether `steer_rad` lies in the steering range.
    pub fn in_range(&self, steer_rad: f64) -> bool {
        (self.steer_min_rad..=self.steer_max_rad).contains(&steer_rad)
    }

    /// `steer_rad` clamped into the steering range (NaN becomes the range's middle).
    pub fn clamp_steer(&self, steer_rad: f64) -> f64 {
        if steer_rad.is_nan() {
            return 0.5 * (self.steer_min_rad + self.steer_max_rad);
        }
        steer_rad.clamp(self.steer_min_rad, self.steer_max_rad)
    }

    fn validate(&self, index: usize) -> Result<(), GeometryError> {
        let fail = |reason: String| GeometryError::Wheel {
            index,
            name: self.name.clone(),
            reason,
        };
        let all = [
            self.steer_axis_in_base_m.x,
            self.steer_axis_in_base_m.y,
            self.contact_offset_m,
            self.steer_min_rad,
            self.steer_max_rad,
            self.max_steer_rate_radps,
            self.max_drive_speed_mps,
            self.max_drive_accel_mps2,
        ];
        if all.iter().any(|v| !v.is_finite()) {
            return Err(fail("has a non-finite value".into()));
        }
        let span = self.steer_max_rad - self.steer_min_rad;
        if !(PI..2.0 * PI).contains(&span) {
            return Err(fail(format!(
                "steering range must span [pi, 2 pi) so every rolling line is reachable \
                 exactly once or twice, spans {span}"
            )));
        }
        for (what, v) in [
            ("max_steer_rate_radps", self.max_steer_rate_radps),
            ("max_drive_speed_mps", self.max_drive_speed_mps),
            ("max_drive_accel_mps2", self.max_drive_accel_mps2),
        ] {
            if v <= 0.0 {
                return Err(fail(format!("{what} must be > 0, is {v}")));
            }
        }
        Ok(())
    }
}

/// The four wheels of the base, validated: finite, a usable steering range, positive limits,
/// and contact points that can never coincide (so odometry is always well posed).
#[derive(Debug, Clone, PartialEq)]
pub struct SteeringGeometry {
    wheels: [WheelGeometry; WHEEL_COUNT],
}

/// A wheel layout the steering cannot work with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeometryError {
    /// Not four wheels.
    #[error("AZIMUT-3 has {WHEEL_COUNT} wheel modules, the description lists {0}")]
    WheelCount(usize),
    /// One wheel is invalid.
    #[error("wheel {index} ({name}) {reason}")]
    Wheel {
        /// Index in the description.
        index: usize,
        /// Its name.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// Two wheels' contact points can come closer than 1 mm (degenerate layout).
    #[error(
        "wheels {a} and {b}: steering axes {distance_m} m apart, their contact points can coincide"
    )]
    Degenerate {
        /// First wheel index.
        a: usize,
        /// Second wheel index.
        b: usize,
        /// Distance between their steering axes.
        distance_m: f64,
    },
}

impl SteeringGeometry {
    /// Validates four wheels.
    pub fn new(wheels: [WheelGeometry; WHEEL_COUNT]) -> Result<Self, GeometryError> {
        for (i, w) in wheels.iter().enumerate() {
            w.validate(i)?;
        }
        for a in 0..WHEEL_COUNT {
            for b in a + 1..WHEEL_COUNT {
                let (wa, wb) = (&wheels[a], &wheels[b]);
                let distance_m = (wa.steer_axis_in_base_m - wb.steer_axis_in_base_m).norm();
                let reach = wa.contact_offset_m.abs() + wb.contact_offset_m.abs();
                if distance_m <= reach + MIN_CONTACT_SEPARATION_M {
                    return Err(GeometryError::Degenerate { a, b, distance_m });
                }
            }
        }
        Ok(SteeringGeometry { wheels })
    }

    /// The steering geometry of a robot description's base.
    pub fn from_description(base: &BaseDescription) -> Result<Self, GeometryError> {
        let wheels: Vec<WheelGeometry> = base
            .wheels
            .iter()
            .map(WheelGeometry::from_description)
            .collect();
        let n = wheels.len();
        let wheels: [WheelGeometry; WHEEL_COUNT] = wheels
            .try_into()
            .map_err(|_| GeometryError::WheelCount(n))?;
        Self::new(wheels)
    }

    /// The wheels, in description order.
    pub fn wheels(&self) -> &[WheelGeometry; WHEEL_COUNT] {
        &self.wheels
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use handguide_protocol::robot::RobotDescription;

    #[test]
    fn irl1_is_accepted_and_degenerate_layouts_are_refused() {
        let base = RobotDescription::irl1().base;
        let g = SteeringGeometry::from_description(&base).unwrap();
        // Left wheels' contact points sit outward (+y) at s = 0.
        let fl = &g.wheels()[0];
        assert!((fl.contact_point_in_base_m(0.0) - Vector2::new(0.21, 0.25)).norm() < 1e-12);

        let mut b = base.clone();
        b.wheels.pop();
        assert_eq!(
            SteeringGeometry::from_description(&b),
            Err(GeometryError::WheelCount(3))
        );

        let mut b = base.clone();
        b.wheels[1].steer_axis_xy_m = b.wheels[0].steer_axis_xy_m;
        assert!(matches!(
            SteeringGeometry::from_description(&b),
            Err(GeometryError::Degenerate { a: 0, b: 1, .. })
        ));

        let mut b = base.clone();
        b.wheels[2].steer_max_rad = 1.0;
        assert!(matches!(
            SteeringGeometry::from_description(&b),
            Err(GeometryError::Wheel { index: 2, .. })
        ));

        let mut b = base.clone();
        b.wheels[3].contact_offset_m = f64::NAN;
        assert!(SteeringGeometry::from_description(&b).is_err());

        let mut b = base;
        b.wheels[0].max_drive_accel_mps2 = 0.0;
        assert!(SteeringGeometry::from_description(&b).is_err());
    }
}

//! Fixed-point scaling of physical values into 16-bit frame fields.
//!
//! `raw = round(value / resolution)`, `value = raw × resolution`, so a round trip is off by
//! at most half a resolution step. Encoding never saturates or wraps: a value whose rounded
//! raw falls outside the field's range is refused with a typed error. Signed fields use
//! `-32767..=32767` (symmetric); `-32768` is reserved and refused on decode. All fields are
//! little-endian.

use super::CanLayoutError;

/// A signed 16-bit field: `±32767 × resolution`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignedScale {
    /// Value of one raw step, in the field's SI unit.
    pub resolution: f64,
}

impl SignedScale {
    /// Largest raw magnitude.
    pub const RAW_MAX: i16 = i16::MAX;

    /// Largest encodable magnitude, in SI units.
    pub fn max(&self) -> f64 {
        f64::from(Self::RAW_MAX) * self.resolution
    }

    /// The raw value for `value`, refused if non-finite or out of range.
    pub fn encode(&self, field: &'static str, value: f64) -> Result<i16, CanLayoutError> {
        let raw = quantise(field, value, self.resolution)?;
        let limit = f64::from(Self::RAW_MAX);
        if (-limit..=limit).contains(&raw) {
            Ok(raw as i16)
        } else {
            Err(CanLayoutError::OutOfRange {
                field,
                value,
                min: -self.max(),
                max: self.max(),
            })
        }
    }

    /// The value of `raw`, refusing the reserved `-32768`.
    pub fn decode(&self, field: &'static str, raw: i16) -> Result<f64, CanLayoutError> {
        if raw == i16::MIN {
            Err(CanLayoutError::ReservedValue { field })
        } else {
            Ok(f64::from(raw) * self.resolution)
        }
    }
}

/// An unsigned 16-bit field: `0..=65535 × resolution`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnsignedScale {
    /// Value of one raw step, in the field's SI unit.
    pub resolution: f64,
}

impl UnsignedScale {
    /// Largest encodable value, in SI units.
    pub fn max(&self) -> f64 {
        f64::from(u16::MAX) * self.resolution
    }

    /// The raw value for `value`, refused if non-finite, negative or too large.
    pub fn encode(&self, field: &'static str, value: f64) -> Result<u16, CanLayoutError> {
        let raw = quantise(field, value, self.resolution)?;
        if (0.0..=f64::from(u16::MAX)).contains(&raw) {
            Ok(raw as u16)
        } else {
            Err(CanLayoutError::OutOfRange {
                field,
                value,
                min: 0.0,
                max: self.max(),
            })
        }
    }

    /// The value of `raw`.
    pub fn decode(&self, raw: u16) -> f64 {
        f64::from(raw) * self.resolution
    }
}

fn quantise(field: &'static str, value: f64, resolution: f64) -> Result<f64, CanLayoutError> {
    if value.is_finite() {
        Ok((value / resolution).round())
    } else {
        Err(CanLayoutError::NonFinite { field })
    }
}

/// Reads a little-endian `i16` at `at` (the caller has checked the length).
pub(crate) fn get_i16(data: &[u8], at: usize) -> i16 {
    i16::from_le_bytes([data[at], data[at + 1]])
}

/// Reads a little-endian `u16` at `at` (the caller has checked the length).
pub(crate) fn get_u16(data: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([data[at], data[at + 1]])
}

/// Joint angle: 1e-4 rad, ±3.2767 rad.
pub const JOINT_POSITION_RAD: SignedScale = SignedScale { resolution: 1e-4 };
/// Joint speed: 1e-3 rad/s, ±32.767 rad/s.
pub const JOINT_VELOCITY_RADPS: SignedScale = SignedScale { resolution: 1e-3 };
/// Joint torque: 1e-3 N·m, ±32.767 N·m.
pub const JOINT_TORQUE_NM: SignedScale = SignedScale { resolution: 1e-3 };
/// Joint stiffness: 1e-2 N·m/rad, 0 to 655.35 N·m/rad.
pub const STIFFNESS_NM_PER_RAD: UnsignedScale = UnsignedScale { resolution: 1e-2 };
/// Joint damping: 1e-3 N·m·s/rad, 0 to 65.535 N·m·s/rad.
pub const DAMPING_NMS_PER_RAD: UnsignedScale = UnsignedScale { resolution: 1e-3 };
/// Steer angle: 1e-4 rad, ±3.2767 rad.
pub const STEER_RAD: SignedScale = SignedScale { resolution: 1e-4 };
/// Drive (contact point) speed: 1e-4 m/s, ±3.2767 m/s.
pub const DRIVE_MPS: SignedScale = SignedScale { resolution: 1e-4 };
/// Steer motor torque: 1e-3 N·m, ±32.767 N·m.
pub const STEER_TORQUE_NM: SignedScale = SignedScale { resolution: 1e-3 };

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const SIGNED: [SignedScale; 6] = [
        JOINT_POSITION_RAD,
        JOINT_VELOCITY_RADPS,
        JOINT_TORQUE_NM,
        STEER_RAD,
        DRIVE_MPS,
        STEER_TORQUE_NM,
    ];
    const UNSIGNED: [UnsignedScale; 2] = [STIFFNESS_NM_PER_RAD, DAMPING_NMS_PER_RAD];

    proptest! {
        #[test]
        fn signed_round_trip_within_half_a_step(i in 0..SIGNED.len(), u in -1.0..=1.0f64) {
            let s = SIGNED[i];
            let v = u * s.max();
            let back = s.decode("x", s.encode("x", v).unwrap()).unwrap();
            prop_assert!((back - v).abs() <= s.resolution * (0.5 + 1e-9), "{v} -> {back}");
        }

        #[test]
        fn unsigned_round_trip_within_half_a_step(i in 0..UNSIGNED.len(), u in 0.0..=1.0f64) {
            let s = UNSIGNED[i];
            let v = u * s.max();
            let back = s.decode(s.encode("x", v).unwrap());
            prop_assert!((back - v).abs() <= s.resolution * (0.5 + 1e-9), "{v} -> {back}");
        }
    }

    #[test]
    fn documented_ranges() {
        assert!((JOINT_POSITION_RAD.max() - 3.2767).abs() < 1e-12);
        assert!((JOINT_TORQUE_NM.max() - 32.767).abs() < 1e-12);
        assert!((DRIVE_MPS.max() - 3.2767).abs() < 1e-12);
        assert!((STIFFNESS_NM_PER_RAD.max() - 655.35).abs() < 1e-9);
        assert!((DAMPING_NMS_PER_RAD.max() - 65.535).abs() < 1e-12);
    }

    #[test]
    fn refuses_instead_of_saturating() {
        let s = JOINT_POSITION_RAD;
        assert_eq!(s.encode("p", 3.2767), Ok(32767));
        assert_eq!(s.encode("p", -3.2767), Ok(-32767));
        // 3.27675 rounds to 32768: refused, not clamped to 32767.
        assert!(matches!(
            s.encode("p", 3.27676),
            Err(CanLayoutError::OutOfRange { field: "p", .. })
        ));
        assert!(matches!(
            s.encode("p", -4.0),
            Err(CanLayoutError::OutOfRange { .. })
        ));
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            assert_eq!(
                s.encode("p", bad),
                Err(CanLayoutError::NonFinite { field: "p" })
            );
            assert!(STIFFNESS_NM_PER_RAD.encode("k", bad).is_err());
        }
        assert!(STIFFNESS_NM_PER_RAD.encode("k", -0.01).is_err());
        assert_eq!(STIFFNESS_NM_PER_RAD.encode("k", -0.004), Ok(0));
        assert!(STIFFNESS_NM_PER_RAD.encode("k", 655.36).is_err());
        assert_eq!(
            s.decode("p", i16::MIN),
            Err(CanLayoutError::ReservedValue { field: "p" })
        );
    }
}

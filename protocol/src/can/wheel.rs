//! Wheel module frames (IRL-1 nodes 9..=12): one steering and one drive motor each.
//!
//! The module servoes the steer angle and the contact-point speed itself, within its own
//! rate and acceleration limits; the base host sends a [`WheelCommand`] every exchange period
//! and reads a [`WheelFeedback`] back.

use super::CanLayoutError;
use super::fixed::{DRIVE_MPS, STEER_RAD, STEER_TORQUE_NM, get_i16};
use super::id::FunctionCode;
use super::layout::{DeviceFrame, DeviceStatus, enable_from_byte, enable_to_byte};

/// Base host → wheel module, 5 bytes: `steer i16 | drive i16 | flags` (bit 0 enable).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelCommand {
    /// Steer angle setpoint, rad (1e-4 rad, ±3.2767 rad).
    pub steer_rad: f64,
    /// Contact-point speed setpoint, m/s (1e-4 m/s, ±3.2767 m/s).
    pub drive_mps: f64,
    /// Enable the power stages; false means zero drive speed with the steering held.
    pub enable: bool,
}

impl DeviceFrame for WheelCommand {
    const FUNCTION: FunctionCode = FunctionCode::WheelCommand;
    const LEN: usize = 5;

    fn write_payload(&self, out: &mut [u8]) -> Result<(), CanLayoutError> {
        let s = STEER_RAD.encode("steer_rad", self.steer_rad)?;
        let v = DRIVE_MPS.encode("drive_mps", self.drive_mps)?;
        out[0..2].copy_from_slice(&s.to_le_bytes());
        out[2..4].copy_from_slice(&v.to_le_bytes());
        out[4] = enable_to_byte(self.enable);
        Ok(())
    }

    fn read_payload(d: &[u8]) -> Result<Self, CanLayoutError> {
        Ok(WheelCommand {
            steer_rad: STEER_RAD.decode("steer_rad", get_i16(d, 0))?,
            drive_mps: DRIVE_MPS.decode("drive_mps", get_i16(d, 2))?,
            enable: enable_from_byte(d[4])?,
        })
    }
}

/// Wheel module → base host, 7 bytes: `steer i16 | drive i16 | steer torque i16 | status`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelFeedback {
    /// Measured steer angle, rad (1e-4 rad, ±3.2767 rad).
    pub steer_rad: f64,
    /// Measured contact-point speed, m/s (1e-4 m/s, ±3.2767 m/s).
    pub drive_mps: f64,
    /// Steering motor torque, N·m (1e-3 N·m, ±32.767 N·m).
    pub steer_torque_nm: f64,
    /// Module status.
    pub status: DeviceStatus,
}

impl DeviceFrame for WheelFeedback {
    const FUNCTION: FunctionCode = FunctionCode::WheelFeedback;
    const LEN: usize = 7;

    fn write_payload(&self, out: &mut [u8]) -> Result<(), CanLayoutError> {
        let s = STEER_RAD.encode("steer_rad", self.steer_rad)?;
        let v = DRIVE_MPS.encode("drive_mps", self.drive_mps)?;
        let t = STEER_TORQUE_NM.encode("steer_torque_nm", self.steer_torque_nm)?;
        out[0..2].copy_from_slice(&s.to_le_bytes());
        out[2..4].copy_from_slice(&v.to_le_bytes());
        out[4..6].copy_from_slice(&t.to_le_bytes());
        out[6] = self.status.to_byte();
        Ok(())
    }

    fn read_payload(d: &[u8]) -> Result<Self, CanLayoutError> {
        Ok(WheelFeedback {
            steer_rad: STEER_RAD.decode("steer_rad", get_i16(d, 0))?,
            drive_mps: DRIVE_MPS.decode("drive_mps", get_i16(d, 2))?,
            steer_torque_nm: STEER_TORQUE_NM.decode("steer_torque_nm", get_i16(d, 4))?,
            status: DeviceStatus::from_byte(d[6])?,
        })
    }
}

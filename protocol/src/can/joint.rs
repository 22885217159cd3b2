//! Arm joint module frames (IRL-1 nodes 1..=8).
//!
//! A joint module closes its current loop and, optionally, a local impedance loop
//! `τ = τ_cmd + k (q_ref − q) − d q̇` with the gains of the last [`JointGains`] (zero gains,
//! the power-on default, make it a pure torque actuator). The torso host sends a
//! [`JointCommand`] every exchange period and reads a [`JointFeedback`] back.

use super::CanLayoutError;
use super::fixed::{
    DAMPING_NMS_PER_RAD, JOINT_POSITION_RAD, JOINT_TORQUE_NM, JOINT_VELOCITY_RADPS,
    STIFFNESS_NM_PER_RAD, get_i16, get_u16,
};
use super::id::FunctionCode;
use super::layout::{DeviceFrame, DeviceStatus, enable_from_byte, enable_to_byte};

/// Joint module → torso host, 7 bytes: `position i16 | velocity i16 | torque i16 | status`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointFeedback {
    /// Joint angle, rad (resolution 1e-4 rad, range ±3.2767 rad).
    pub position_rad: f64,
    /// Joint speed, rad/s (1e-3 rad/s, ±32.767 rad/s).
    pub velocity_radps: f64,
    /// Measured joint torque, N·m (1e-3 N·m, ±32.767 N·m).
    pub torque_nm: f64,
    /// Module status.
    pub status: DeviceStatus,
}

impl DeviceFrame for JointFeedback {
    const FUNCTION: FunctionCode = FunctionCode::JointFeedback;
    const LEN: usize = 7;

    fn write_payload(&self, out: &mut [u8]) -> Result<(), CanLayoutError> {
        let p = JOINT_POSITION_RAD.encode("position_rad", self.position_rad)?;
        let v = JOINT_VELOCITY_RADPS.encode("velocity_radps", self.velocity_radps)?;
        let t = JOINT_TORQUE_NM.encode("torque_nm", self.torque_nm)?;
        out[0..2].copy_from_slice(&p.to_le_bytes());
        out[2..4].copy_from_slice(&v.to_le_bytes());
        out[4..6].copy_from_slice(&t.to_le_bytes());
        out[6] = self.status.to_byte();
        Ok(())
    }

    fn read_payload(d: &[u8]) -> Result<Self, CanLayoutError> {
        Ok(JointFeedback {
            position_rad: JOINT_POSITION_RAD.decode("position_rad", get_i16(d, 0))?,
            velocity_radps: JOINT_VELOCITY_RADPS.decode("velocity_radps", get_i16(d, 2))?,
            torque_nm: JOINT_TORQUE_NM.decode("torque_nm", get_i16(d, 4))?,
            status: DeviceStatus::from_byte(d[6])?,
        })
    }
}

/// Torso host → joint module, 3 bytes: `torque i16 | flags` (bit 0 enable).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointCommand {
    /// Torque setpoint (feed-forward when the local impedance loop is in use), N·m
    /// (1e-3 N·m, ±32.767 N·m).
    pub torque_nm: f64,
    /// Enable the power stage; false means zero torque.
    pub enable: bool,
}

impl DeviceFrame for JointCommand {
    const FUNCTION: FunctionCode = FunctionCode::JointCommand;
    const LEN: usize = 3;

    fn write_payload(&self, out: &mut [u8]) -> Result<(), CanLayoutError> {
        let t = JOINT_TORQUE_NM.encode("torque_nm", self.torque_nm)?;
        out[0..2].copy_from_slice(&t.to_le_bytes());
        out[2] = enable_to_byte(self.enable);
        Ok(())
    }

    fn read_payload(d: &[u8]) -> Result<Self, CanLayoutError> {
        Ok(JointCommand {
            torque_nm: JOINT_TORQUE_NM.decode("torque_nm", get_i16(d, 0))?,
            enable: enable_from_byte(d[2])?,
        })
    }
}

/// Torso host → joint module, 6 bytes: `stiffness u16 | damping u16 | reference i16`.
/// The module's local impedance loop; all zero (the default) disables it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct JointGains {
    /// Stiffness `k`, N·m/rad (1e-2 N·m/rad, 0 to 655.35).
    pub stiffness_nm_per_rad: f64,
    /// Damping `d`, N·m·s/rad (1e-3 N·m·s/rad, 0 to 65.535).
    pub damping_nms_per_rad: f64,
    /// Spring reference angle `q_ref`, rad (1e-4 rad, ±3.2767 rad).
    pub reference_rad: f64,
}

impl DeviceFrame for JointGains {
    const FUNCTION: FunctionCode = FunctionCode::JointGains;
    const LEN: usize = 6;

    fn write_payload(&self, out: &mut [u8]) -> Result<(), CanLayoutError> {
        let k = STIFFNESS_NM_PER_RAD.encode("stiffness_nm_per_rad", self.stiffness_nm_per_rad)?;
        let d = DAMPING_NMS_PER_RAD.encode("damping_nms_per_rad", self.damping_nms_per_rad)?;
        let r = JOINT_POSITION_RAD.encode("reference_rad", self.reference_rad)?;
        out[0..2].copy_from_slice(&k.to_le_bytes());
        out[2..4].copy_from_slice(&d.to_le_bytes());
        out[4..6].copy_from_slice(&r.to_le_bytes());
        Ok(())
    }

    fn read_payload(d: &[u8]) -> Result<Self, CanLayoutError> {
        Ok(JointGains {
            stiffness_nm_per_rad: STIFFNESS_NM_PER_RAD.decode(get_u16(d, 0)),
            damping_nms_per_rad: DAMPING_NMS_PER_RAD.decode(get_u16(d, 2)),
            reference_rad: JOINT_POSITION_RAD.decode("reference_rad", get_i16(d, 4))?,
        })
    }
}

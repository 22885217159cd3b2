//! `<ns>/torso/arm/<side>/wrench`: the force a person applies at one arm's gripper, as the
//! guide node estimates it (paper section II, docs/DESIGN.md §4).

use serde::{Deserialize, Serialize};

use super::{Message, bounds};
use crate::header::Header;
use crate::robot::ArmSide;
use crate::validate::{ValidationError, check, check_all};

/// Which force estimate produced an [`ArmWrench`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum EstimatorMode {
    /// The paper's virtual spring along `r_2H` (`f_A = k_A Δl_A r̂_2H`). Wire: `"paper"`.
    Paper,
    /// The exact static value from the elbow torque. Wire: `"exact"`.
    Exact,
}

/// The estimated end-point force of one arm, in `{B}` (x forward, y left, z up).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ArmWrench {
    /// Envelope.
    pub header: Header,
    /// Which arm.
    pub side: ArmSide,
    /// Estimated force at the gripper `f_H = f_A + f_S`, N, in `{B}`.
    pub force_base_n: [f64; 3],
    /// Torque of that force about the base z axis, `(r_BH × f_H)_z`, N·m.
    pub torque_base_z_nm: f64,
    /// Component `f_A` along the shoulder-tilt-to-hand line, N, in `{B}`.
    pub f_a_base_n: [f64; 3],
    /// Component `f_S` along the tilt axis `Z3`, N, in `{B}`.
    pub f_s_base_n: [f64; 3],
    /// Gripper position `r_BH`, m, in `{B}`.
    pub hand_in_base_m: [f64; 3],
    /// Shoulder tilt angle used by the guidance (an arm raised above a threshold means
    /// "rotate on the spot"), rad.
    pub shoulder_tilt_rad: f64,
    /// External torque on the shoulder pan joint, `k1 Δθ1`, N·m.
    pub pan_torque_nm: f64,
    /// Which estimate this is.
    pub mode: EstimatorMode,
    /// False when the estimate is not usable (moment arm near zero, stale joint data); the
    /// forces are then zero and must not be used to move the base.
    pub valid: bool,
}

impl Message for ArmWrench {
    const KIND: &'static str = "arm_wrench";

    fn header(&self) -> &Header {
        &self.header
    }

    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        check_all("force_base_n", &self.force_base_n, bounds::FORCE_N)?;
        check(
            "torque_base_z_nm",
            self.torque_base_z_nm,
            bounds::WRENCH_TORQUE_NM,
        )?;
        check_all("f_a_base_n", &self.f_a_base_n, bounds::FORCE_N)?;
        check_all("f_s_base_n", &self.f_s_base_n, bounds::FORCE_N)?;
        check_all(
            "hand_in_base_m",
            &self.hand_in_base_m,
            bounds::ROBOT_POINT_M,
        )?;
        check(
            "shoulder_tilt_rad",
            self.shoulder_tilt_rad,
            bounds::ANGLE_RAD,
        )?;
        check("pan_torque_nm", self.pan_torque_nm, bounds::JOINT_TORQUE_NM)
    }
}

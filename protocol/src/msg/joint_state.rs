//! `<ns>/torso/arm/<side>/joint_state`: measured joint positions, velocities and torques of
//! one arm.

use arrayvec::ArrayVec;
use serde::{Deserialize, Serialize};

use super::{Message, bounds};
use crate::header::Header;
use crate::robot::ArmSide;
use crate::validate::{ValidationError, check_all, check_len, invalid};

/// One value per joint of an arm, at most [`bounds::MAX_JOINTS`], held inline: a joint state
/// is made, cloned and decoded without touching the heap. On the wire a plain CBOR array (as
/// a `Vec` would be); an array longer than [`bounds::MAX_JOINTS`] is refused while decoding.
pub type JointValues = ArrayVec<f64, { bounds::MAX_JOINTS }>;

/// The joint values of `values`, refused (`None`) beyond [`bounds::MAX_JOINTS`].
pub fn joint_values(values: &[f64]) -> Option<JointValues> {
    JointValues::try_from(values).ok()
}

/// One arm's joints, in the order of the robot description (IRL-1: pan, tilt, roll, elbow).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct JointState {
    /// Envelope.
    pub header: Header,
    /// Which arm.
    pub side: ArmSide,
    /// Joint angles, rad (description convention, `q` before DH offsets).
    pub position_rad: JointValues,
    /// Joint speeds, rad/s.
    pub velocity_radps: JointValues,
    /// Measured joint torques, N·m (positive about the joint axis).
    pub torque_nm: JointValues,
}

impl Message for JointState {
    const KIND: &'static str = "joint_state";

    fn header(&self) -> &Header {
        &self.header
    }

    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }

    fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        let n = self.position_rad.len();
        check_len("position_rad", n, 1, bounds::MAX_JOINTS)?;
        for (field, len) in [
            ("velocity_radps", self.velocity_radps.len()),
            ("torque_nm", self.torque_nm.len()),
        ] {
            if len != n {
                return Err(invalid(
                    field,
                    format!("has {len} joints, position_rad has {n}"),
                ));
            }
        }
        check_all(
            "position_rad",
            &self.position_rad,
            bounds::JOINT_POSITION_RAD,
        )?;
        check_all(
            "velocity_radps",
            &self.velocity_radps,
            bounds::JOINT_VELOCITY_RADPS,
        )?;
        check_all("torque_nm", &self.torque_nm, bounds::JOINT_TORQUE_NM)
    }
}

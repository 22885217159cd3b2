//! handguide's messages as ROS 2 messages and back: the base state as `nav_msgs/Odometry`,
//! `geometry_msgs/TwistStamped` and a `tf2_msgs/TFMessage`, an arm's joint state as
//! `sensor_msgs/JointState`, a hand-force estimate as `geometry_msgs/WrenchStamped`, and a
//! `geometry_msgs/Twist` as a velocity command (docs/ROS2.md, "Topics").

use super::msgs::{
    Header, JointState, Odometry, Quaternion, TfMessage, Time, TransformStamped, Twist,
    TwistStamped, Vector3, WrenchStamped,
};
use super::rmw::{RosName, RosNameError};
use crate::msg::{self, ArmWrench, BaseState, CmdSource, CmdVel};
use crate::validate::ValidationError;

/// The TF frame ids of the robot: the odometry frame and the base frame `{B}`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frames {
    /// Odometry frame (origin where the base node started), e.g. `odom`.
    pub odom: String,
    /// The base frame `{B}` (x forward, y left, z up), e.g. `base_link`.
    pub base: String,
}

impl Frames {
    /// Checked frame ids (ROS name tokens joined by `/`, no leading `/`: tf2 refuses one).
    pub fn new(odom: &str, base: &str) -> Result<Self, RosNameError> {
        for f in [odom, base] {
            if f.starts_with('/') || f.is_empty() {
                return Err(RosNameError::Name {
                    name: f.to_owned(),
                    why: "a frame id is not empty and has no leading '/'",
                });
            }
            RosName::new(f)?;
        }
        Ok(Frames {
            odom: odom.to_owned(),
            base: base.to_owned(),
        })
    }
}

impl Default for Frames {
    fn default() -> Self {
        Frames {
            odom: "odom".into(),
            base: "base_link".into(),
        }
    }
}

fn header(stamp_ns: u64, frame: &str) -> Header {
    Header {
        stamp: Time::from_ns(stamp_ns),
        frame_id: frame.to_owned(),
    }
}

fn base_twist(s: &BaseState) -> Twist {
    Twist {
        linear: Vector3 {
            x: s.twist.x_mps,
            y: s.twist.y_mps,
            z: 0.0,
        },
        angular: Vector3 {
            x: 0.0,
            y: 0.0,
            z: s.twist.yaw_radps,
        },
    }
}

/// The base's odometry: the pose of `{B}` in the odometry frame, its measured twist in
/// `{B}`. Covariances are zero (not estimated).
pub fn odometry(s: &BaseState, frames: &Frames) -> Odometry {
    Odometry {
        header: header(s.header.stamp_ns, &frames.odom),
        child_frame_id: frames.base.clone(),
        position: Vector3 {
            x: s.pose.x_m,
            y: s.pose.y_m,
            z: 0.0,
        },
        orientation: Quaternion::from_yaw(s.pose.yaw_rad),
        pose_covariance: [0.0; 36],
        twist: base_twist(s),
        twist_covariance: [0.0; 36],
    }
}

/// The base's measured twist in `{B}`.
pub fn twist_stamped(s: &BaseState, frames: &Frames) -> TwistStamped {
    TwistStamped {
        header: header(s.header.stamp_ns, &frames.base),
        twist: base_twist(s),
    }
}

/// The odometry frame → base frame transform.
pub fn tf(s: &BaseState, frames: &Frames) -> TfMessage {
    TfMessage {
        transforms: vec![TransformStamped {
            header: header(s.header.stamp_ns, &frames.odom),
            child_frame_id: frames.base.clone(),
            translation: Vector3 {
                x: s.pose.x_m,
                y: s.pose.y_m,
                z: 0.0,
            },
            rotation: Quaternion::from_yaw(s.pose.yaw_rad),
        }],
    }
}

/// The ROS joint names of one arm, in joint order: the robot description's, with the arm's
/// side in front (`left_shoulder_pan`).
pub fn joint_names(robot: &crate::robot::RobotDescription, side: msg::ArmSide) -> Vec<String> {
    robot
        .arms
        .get(side)
        .joints
        .iter()
        .map(|j| format!("{}_{}", side.as_str(), j.name))
        .collect()
}

/// One arm's joints: `names` are the joint names in joint order (the robot description's,
/// with the arm's side in front: `left_shoulder_pan`); position in rad, velocity in rad/s,
/// effort the measured joint torque in N·m. A joint state with another number of joints
/// than names is refused.
pub fn joint_state(s: &msg::JointState, names: &[String]) -> Result<JointState, ValidationError> {
    if s.position_rad.len() != names.len() {
        return Err(ValidationError::Length {
            field: "position_rad".into(),
            len: s.position_rad.len(),
            min: names.len(),
            max: names.len(),
        });
    }
    Ok(JointState {
        header: header(s.header.stamp_ns, ""),
        name: names.to_vec(),
        position: s.position_rad.to_vec(),
        velocity: s.velocity_radps.to_vec(),
        effort: s.torque_nm.to_vec(),
    })
}

/// An arm's estimated hand force as a wrench in `{B}` about its origin: the force `f_H` at
/// the gripper and its moment `r_BH × f_H`. An invalid estimate has zero forces (the
/// protocol's rule), so it reads as a zero wrench.
pub fn wrench(w: &ArmWrench, frames: &Frames) -> WrenchStamped {
    let [fx, fy, fz] = w.force_base_n;
    let [rx, ry, rz] = w.hand_in_base_m;
    WrenchStamped {
        header: header(w.header.stamp_ns, &frames.base),
        force: Vector3 {
            x: fx,
            y: fy,
            z: fz,
        },
        torque: Vector3 {
            x: ry * fz - rz * fy,
            y: rz * fx - rx * fz,
            z: rx * fy - ry * fx,
        },
    }
}

/// A ROS `cmd_vel` as a handguide velocity command from `source`, stamped with `header`:
/// `linear.x`, `linear.y` and `angular.z` are the base's twist in `{B}`; the others are
/// meaningless for a planar base and must be zero (or the command is refused: a client that
/// sends them is not driving this robot as it thinks). Refused too when the command fails
/// the protocol's bounds (non-finite, faster than any base could go).
pub fn cmd_vel(
    t: &Twist,
    source: CmdSource,
    header: crate::Header,
) -> Result<CmdVel, ValidationError> {
    for (field, v) in [
        ("linear.z", t.linear.z),
        ("angular.x", t.angular.x),
        ("angular.y", t.angular.y),
    ] {
        if v != 0.0 {
            return Err(ValidationError::Invalid {
                field: field.into(),
                reason: format!(
                    "{v}: must be 0, a planar base takes linear.x, linear.y and angular.z only"
                ),
            });
        }
    }
    let cmd = CmdVel {
        header,
        source,
        x_mps: t.linear.x,
        y_mps: t.linear.y,
        yaw_radps: t.angular.z,
    };
    use crate::Message;
    cmd.validate()?;
    Ok(cmd)
}

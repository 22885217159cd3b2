//! The ROS 2 messages handguide publishes and accepts, as Rust structs with their plain-CDR
//! encoding ([`RosMessage::to_cdr`]) and decoding ([`RosMessage::from_cdr`]). Field for field
//! the `.msg` definitions of ROS 2 Jazzy ([`super::types`]); names as in ROS.

use super::cdr::{CdrError, CdrReader, CdrWriter};
use super::types::{self, TypeDef};

/// A ROS 2 message with its CDR form.
pub trait RosMessage: Sized {
    /// Its type description.
    const TYPE: &'static TypeDef;
    /// Writes the fields.
    fn write(&self, w: &mut CdrWriter);
    /// Reads the fields.
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError>;

    /// The whole payload: encapsulation header and body.
    fn to_cdr(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.write(&mut w);
        w.finish()
    }

    /// A whole payload, refused if malformed or with bytes left over.
    fn from_cdr(payload: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(payload)?;
        let m = Self::read(&mut r)?;
        r.finish()?;
        Ok(m)
    }
}

/// `builtin_interfaces/msg/Time`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Time {
    /// Seconds.
    pub sec: i32,
    /// Nanoseconds, `< 1e9`.
    pub nanosec: u32,
}

impl Time {
    /// A time from nanoseconds (Unix time on the robot, simulated time in simulation);
    /// seconds saturate at `i32::MAX` (ROS 2's own limit, in 2038).
    pub fn from_ns(ns: u64) -> Self {
        match i32::try_from(ns / 1_000_000_000) {
            Ok(sec) => Time {
                sec,
                nanosec: (ns % 1_000_000_000) as u32,
            },
            Err(_) => Time {
                sec: i32::MAX,
                nanosec: 999_999_999,
            },
        }
    }
}

impl RosMessage for Time {
    const TYPE: &'static TypeDef = &types::TIME;
    fn write(&self, w: &mut CdrWriter) {
        w.i32(self.sec);
        w.u32(self.nanosec);
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Time {
            sec: r.i32("stamp.sec")?,
            nanosec: r.u32("stamp.nanosec")?,
        })
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Header {
    /// Stamp.
    pub stamp: Time,
    /// Frame of the data.
    pub frame_id: String,
}

impl RosMessage for Header {
    const TYPE: &'static TypeDef = &types::HEADER;
    fn write(&self, w: &mut CdrWriter) {
        self.stamp.write(w);
        w.string(&self.frame_id);
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Header {
            stamp: Time::read(r)?,
            frame_id: r.string("header.frame_id")?,
        })
    }
}

/// `geometry_msgs/msg/Vector3` (also the layout of `Point`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

impl RosMessage for Vector3 {
    const TYPE: &'static TypeDef = &types::VECTOR3;
    fn write(&self, w: &mut CdrWriter) {
        w.f64(self.x);
        w.f64(self.y);
        w.f64(self.z);
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Vector3 {
            x: r.f64("x")?,
            y: r.f64("y")?,
            z: r.f64("z")?,
        })
    }
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Quaternion {
    /// A rotation by `yaw_rad` about z.
    pub fn from_yaw(yaw_rad: f64) -> Self {
        let (s, c) = (yaw_rad / 2.0).sin_cos();
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: s,
            w: c,
        }
    }
}

impl Default for Quaternion {
    /// The identity (the `.msg` default `w = 1`).
    fn default() -> Self {
        Quaternion::from_yaw(0.0)
    }
}

impl RosMessage for Quaternion {
    const TYPE: &'static TypeDef = &types::QUATERNION;
    fn write(&self, w: &mut CdrWriter) {
        for v in [self.x, self.y, self.z, self.w] {
            w.f64(v);
        }
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Quaternion {
            x: r.f64("x")?,
            y: r.f64("y")?,
            z: r.f64("z")?,
            w: r.f64("w")?,
        })
    }
}

/// `geometry_msgs/msg/Twist`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Twist {
    /// Linear velocity, m/s.
    pub linear: Vector3,
    /// Angular velocity, rad/s.
    pub angular: Vector3,
}

impl RosMessage for Twist {
    const TYPE: &'static TypeDef = &types::TWIST;
    fn write(&self, w: &mut CdrWriter) {
        self.linear.write(w);
        self.angular.write(w);
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(Twist {
            linear: Vector3::read(r)?,
            angular: Vector3::read(r)?,
        })
    }
}

/// `geometry_msgs/msg/TwistStamped`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TwistStamped {
    /// Header.
    pub header: Header,
    /// Twist.
    pub twist: Twist,
}

impl RosMessage for TwistStamped {
    const TYPE: &'static TypeDef = &types::TWIST_STAMPED;
    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        self.twist.write(w);
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(TwistStamped {
            header: Header::read(r)?,
            twist: Twist::read(r)?,
        })
    }
}

/// `geometry_msgs/msg/WrenchStamped` (its `Wrench` inlined).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct WrenchStamped {
    /// Header.
    pub header: Header,
    /// Force, N.
    pub force: Vector3,
    /// Torque, N·m.
    pub torque: Vector3,
}

impl RosMessage for WrenchStamped {
    const TYPE: &'static TypeDef = &types::WRENCH_STAMPED;
    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        self.force.write(w);
        self.torque.write(w);
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(WrenchStamped {
            header: Header::read(r)?,
            force: Vector3::read(r)?,
            torque: Vector3::read(r)?,
        })
    }
}

/// `nav_msgs/msg/Odometry` (its `PoseWithCovariance` and `TwistWithCovariance` inlined).
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry {
    /// Header: the odometry frame.
    pub header: Header,
    /// The frame the twist is in (the base).
    pub child_frame_id: String,
    /// Position of the child frame in the header's frame, m.
    pub position: Vector3,
    /// Orientation of the child frame in the header's frame.
    pub orientation: Quaternion,
    /// Pose covariance, row-major (x, y, z, rot x, rot y, rot z).
    pub pose_covariance: [f64; 36],
    /// Twist of the child frame, in the child frame.
    pub twist: Twist,
    /// Twist covariance, row-major.
    pub twist_covariance: [f64; 36],
}

impl RosMessage for Odometry {
    const TYPE: &'static TypeDef = &types::ODOMETRY;
    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.string(&self.child_frame_id);
        self.position.write(w);
        self.orientation.write(w);
        for v in self.pose_covariance {
            w.f64(v);
        }
        self.twist.write(w);
        for v in self.twist_covariance {
            w.f64(v);
        }
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        let header = Header::read(r)?;
        let child_frame_id = r.string("child_frame_id")?;
        let position = Vector3::read(r)?;
        let orientation = Quaternion::read(r)?;
        let mut pose_covariance = [0.0; 36];
        for v in &mut pose_covariance {
            *v = r.f64("pose.covariance")?;
        }
        let twist = Twist::read(r)?;
        let mut twist_covariance = [0.0; 36];
        for v in &mut twist_covariance {
            *v = r.f64("twist.covariance")?;
        }
        Ok(Odometry {
            header,
            child_frame_id,
            position,
            orientation,
            pose_covariance,
            twist,
            twist_covariance,
        })
    }
}

/// `sensor_msgs/msg/JointState`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JointState {
    /// Header.
    pub header: Header,
    /// Joint names.
    pub name: Vec<String>,
    /// Positions, rad.
    pub position: Vec<f64>,
    /// Velocities, rad/s.
    pub velocity: Vec<f64>,
    /// Efforts, N·m.
    pub effort: Vec<f64>,
}

impl RosMessage for JointState {
    const TYPE: &'static TypeDef = &types::JOINT_STATE;
    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.count(self.name.len());
        for n in &self.name {
            w.string(n);
        }
        w.f64_seq(&self.position);
        w.f64_seq(&self.velocity);
        w.f64_seq(&self.effort);
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        let header = Header::read(r)?;
        let n = r.count("name", 5)?;
        let name = (0..n).map(|_| r.string("name")).collect::<Result<_, _>>()?;
        Ok(JointState {
            header,
            name,
            position: r.f64_seq("position")?,
            velocity: r.f64_seq("velocity")?,
            effort: r.f64_seq("effort")?,
        })
    }
}

/// `geometry_msgs/msg/TransformStamped` (its `Transform` inlined).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TransformStamped {
    /// Header: the parent frame.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// Translation of the child in the parent, m.
    pub translation: Vector3,
    /// Rotation of the child in the parent.
    pub rotation: Quaternion,
}

impl RosMessage for TransformStamped {
    const TYPE: &'static TypeDef = &types::TRANSFORM_STAMPED;
    fn write(&self, w: &mut CdrWriter) {
        self.header.write(w);
        w.string(&self.child_frame_id);
        self.translation.write(w);
        self.rotation.write(w);
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        Ok(TransformStamped {
            header: Header::read(r)?,
            child_frame_id: r.string("child_frame_id")?,
            translation: Vector3::read(r)?,
            rotation: Quaternion::read(r)?,
        })
    }
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TfMessage {
    /// Transforms.
    pub transforms: Vec<TransformStamped>,
}

impl RosMessage for TfMessage {
    const TYPE: &'static TypeDef = &types::TF_MESSAGE;
    fn write(&self, w: &mut CdrWriter) {
        w.count(self.transforms.len());
        for t in &self.transforms {
            t.write(w);
        }
    }
    fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        // A transform is at least 2 strings' lengths, a stamp and 7 doubles.
        let n = r.count("transforms", 8 + 8 + 56)?;
        let transforms = (0..n)
            .map(|_| TransformStamped::read(r))
            .collect::<Result<_, _>>()?;
        Ok(TfMessage { transforms })
    }
}

//! The ROS 2 message types handguide speaks, described field by field as their `.msg` files
//! in ROS 2 Jazzy define them (`builtin_interfaces`, `std_msgs`, `geometry_msgs`, `nav_msgs`,
//! `sensor_msgs`, `tf2_msgs`), and what is derived from those descriptions:
//!
//! - [`TypeDef::type_hash`]: the RIHS01 type hash (REP 2011) that rmw_zenoh puts in every key
//!   expression and liveliness token: SHA-256 over the type description in rosidl's JSON form;
//! - [`TypeDef::dds_name`]: the DDS type name rmw_zenoh uses (`geometry_msgs::msg::dds_::Twist_`);
//! - [`TypeDef::ros2msg_schema`]: the `ros2msg` schema text an MCAP `cdr` channel carries.
//!
//! One description per type, so the hash, the schema and the CDR layout cannot drift apart:
//! the tests walk the CDR payloads by these descriptions (docs/ROS2.md, "Type hashes").

use sha2::{Digest, Sha256};

/// A field's element type.
#[derive(Debug, Clone, Copy)]
pub enum Base {
    /// `int32`.
    Int32,
    /// `uint32`.
    Uint32,
    /// `float64`.
    Float64,
    /// `string` (unbounded).
    String,
    /// Another message.
    Nested(&'static TypeDef),
}

/// A field's shape.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Shape {
    /// One value.
    One,
    /// A fixed-size array `T[N]`.
    Array(u64),
    /// An unbounded sequence `T[]`.
    Sequence,
}

/// One field of a message.
#[derive(Debug, Clone, Copy)]
pub struct FieldDef {
    /// Field name.
    pub name: &'static str,
    /// Element type.
    pub base: Base,
    /// Shape.
    pub shape: Shape,
}

/// A ROS 2 message type.
#[derive(Debug)]
pub struct TypeDef {
    /// Package (`geometry_msgs`).
    pub package: &'static str,
    /// Type name (`Twist`).
    pub name: &'static str,
    /// Fields, in `.msg` order (the CDR order).
    pub fields: &'static [FieldDef],
}

const fn one(name: &'static str, base: Base) -> FieldDef {
    FieldDef {
        name,
        base,
        shape: Shape::One,
    }
}

const XYZ: &[FieldDef] = &[
    one("x", Base::Float64),
    one("y", Base::Float64),
    one("z", Base::Float64),
];
const XYZW: &[FieldDef] = &[
    one("x", Base::Float64),
    one("y", Base::Float64),
    one("z", Base::Float64),
    one("w", Base::Float64),
];

/// `builtin_interfaces/msg/Time`.
pub static TIME: TypeDef = TypeDef {
    package: "builtin_interfaces",
    name: "Time",
    fields: &[one("sec", Base::Int32), one("nanosec", Base::Uint32)],
};
/// `std_msgs/msg/Header`.
pub static HEADER: TypeDef = TypeDef {
    package: "std_msgs",
    name: "Header",
    fields: &[
        one("stamp", Base::Nested(&TIME)),
        one("frame_id", Base::String),
    ],
};
/// `geometry_msgs/msg/Vector3`.
pub static VECTOR3: TypeDef = TypeDef {
    package: "geometry_msgs",
    name: "Vector3",
    fields: XYZ,
};
/// `geometry_msgs/msg/Point`.
pub static POINT: TypeDef = TypeDef {
    package: "geometry_msgs",
    name: "Point",
    fields: XYZ,
};
/// `geometry_msgs/msg/Quaternion` (`w` defaults to 1 in the `.msg`; defaults are not hashed).
pub static QUATERNION: TypeDef = TypeDef {
    package: "geometry_msgs",
    name: "Quaternion",
    fields: XYZW,
};
/// `geometry_msgs/msg/Pose`.
pub static POSE: TypeDef = TypeDef {
    package: "geometry_msgs",
    name: "Pose",
    fields: &[
        one("position", Base::Nested(&POINT)),
        one("orientation", Base::Nested(&QUATERNION)),
    ],
};
/// `geometry_msgs/msg/PoseWithCovariance`.
pub static POSE_WITH_COVARIANCE: TypeDef = TypeDef {
    package: "geometry_msgs",
    name: "PoseWithCovariance",
    fields: &[
        one("pose", Base::Nested(&POSE)),
        FieldDef {
            name: "covariance",
            base: Base::Float64,
            shape: Shape::Array(36),
        },
    ],
};
/// `geometry_msgs/msg/Twist`.
pub static TWIST: TypeDef = TypeDef {
    package: "geometry_msgs",
    name: "Twist",
    fields: &[
        one("linear", Base::Nested(&VECTOR3)),
        one("angular", Base::Nested(&VECTOR3)),
    ],
};
/// `geometry_msgs/msg/TwistWithCovariance`.
pub static TWIST_WITH_COVARIANCE: TypeDef = TypeDef {
    package: "geometry_msgs",
    name: "TwistWithCovariance",
    fields: &[
        one("twist", Base::Nested(&TWIST)),
        FieldDef {
            name: "covariance",
            base: Base::Float64,
            shape: Shape::Array(36),
        },
    ],
};
/// `geometry_msgs/msg/TwistStamped`.
pub static TWIST_STAMPED: TypeDef = TypeDef {
    package: "geometry_msgs",
    name: "TwistStamped",
    fields: &[
        one("header", Base::Nested(&HEADER)),
        one("twist", Base::Nested(&TWIST)),
    ],
};
/// `geometry_msgs/msg/Wrench`.
pub static WRENCH: TypeDef = TypeDef {
    package: "geometry_msgs",
    name: "Wrench",
    fields: &[
        one("force", Base::Nested(&VECTOR3)),
        one("torque", Base::Nested(&VECTOR3)),
    ],
};
/// `geometry_msgs/msg/WrenchStamped`.
pub static WRENCH_STAMPED: TypeDef = TypeDef {
    package: "geometry_msgs",
    name: "WrenchStamped",
    fields: &[
        one("header", Base::Nested(&HEADER)),
        one("wrench", Base::Nested(&WRENCH)),
    ],
};
/// `geometry_msgs/msg/Transform`.
pub static TRANSFORM: TypeDef = TypeDef {
    package: "geometry_msgs",
    name: "Transform",
    fields: &[
        one("translation", Base::Nested(&VECTOR3)),
        one("rotation", Base::Nested(&QUATERNION)),
    ],
};
/// `geometry_msgs/msg/TransformStamped`.
pub static TRANSFORM_STAMPED: TypeDef = TypeDef {
    package: "geometry_msgs",
    name: "TransformStamped",
    fields: &[
        one("header", Base::Nested(&HEADER)),
        one("child_frame_id", Base::String),
        one("transform", Base::Nested(&TRANSFORM)),
    ],
};
/// `nav_msgs/msg/Odometry`.
pub static ODOMETRY: TypeDef = TypeDef {
    package: "nav_msgs",
    name: "Odometry",
    fields: &[
        one("header", Base::Nested(&HEADER)),
        one("child_frame_id", Base::String),
        one("pose", Base::Nested(&POSE_WITH_COVARIANCE)),
        one("twist", Base::Nested(&TWIST_WITH_COVARIANCE)),
    ],
};
/// `sensor_msgs/msg/JointState`.
pub static JOINT_STATE: TypeDef = TypeDef {
    package: "sensor_msgs",
    name: "JointState",
    fields: &[
        one("header", Base::Nested(&HEADER)),
        FieldDef {
            name: "name",
            base: Base::String,
            shape: Shape::Sequence,
        },
        FieldDef {
            name: "position",
            base: Base::Float64,
            shape: Shape::Sequence,
        },
        FieldDef {
            name: "velocity",
            base: Base::Float64,
            shape: Shape::Sequence,
        },
        FieldDef {
            name: "effort",
            base: Base::Float64,
            shape: Shape::Sequence,
        },
    ],
};
/// `tf2_msgs/msg/TFMessage`.
pub static TF_MESSAGE: TypeDef = TypeDef {
    package: "tf2_msgs",
    name: "TFMessage",
    fields: &[FieldDef {
        name: "transforms",
        base: Base::Nested(&TRANSFORM_STAMPED),
        shape: Shape::Sequence,
    }],
};

/// Every type described here.
pub static ALL: [&TypeDef; 17] = [
    &TIME,
    &HEADER,
    &VECTOR3,
    &POINT,
    &QUATERNION,
    &POSE,
    &POSE_WITH_COVARIANCE,
    &TWIST,
    &TWIST_WITH_COVARIANCE,
    &TWIST_STAMPED,
    &WRENCH,
    &WRENCH_STAMPED,
    &TRANSFORM,
    &TRANSFORM_STAMPED,
    &ODOMETRY,
    &JOINT_STATE,
    &TF_MESSAGE,
];

/// Field type ids of `type_description_interfaces/msg/FieldType`.
mod field_type {
    pub const NESTED_TYPE: u8 = 1;
    pub const INT32: u8 = 6;
    pub const UINT32: u8 = 7;
    pub const DOUBLE: u8 = 11;
    pub const STRING: u8 = 17;
    /// Added to the element's id for a fixed-size array.
    pub const ARRAY_OFFSET: u8 = 48;
    /// Added to the element's id for an unbounded sequence.
    pub const UNBOUNDED_SEQUENCE_OFFSET: u8 = 144;
}

impl TypeDef {
    /// `package/msg/Name`, the name type descriptions and `ros2 topic list -t` use.
    pub fn full_name(&self) -> String {
        format!("{}/msg/{}", self.package, self.name)
    }

    /// The DDS type name rmw_zenoh puts in key expressions: `package::msg::dds_::Name_`.
    pub fn dds_name(&self) -> String {
        format!("{}::msg::dds_::{}_", self.package, self.name)
    }

    /// Every type this one refers to, transitively, once each, sorted by full name.
    pub fn referenced(&self) -> Vec<&'static TypeDef> {
        let mut out: Vec<&'static TypeDef> = Vec::new();
        let mut todo: Vec<&'static TypeDef> = nested_of(self);
        while let Some(t) = todo.pop() {
            if !out.iter().any(|o| std::ptr::eq(*o, t)) {
                out.push(t);
                todo.extend(nested_of(t));
            }
        }
        out.sort_by_key(|t| t.full_name());
        out
    }

    /// The type description as rosidl hashes it: `{"type_description": …,
    /// "referenced_type_descriptions": […]}` with Python's `json.dumps` separators `", "` and
    /// `": "`, keys in rosidl's order, no default values.
    pub fn hashed_description(&self) -> String {
        let mut s = String::from("{\"type_description\": ");
        individual(self, &mut s);
        s.push_str(", \"referenced_type_descriptions\": [");
        for (i, t) in self.referenced().into_iter().enumerate() {
            if i > 0 {
                s.push_str(", ");
            }
            individual(t, &mut s);
        }
        s.push_str("]}");
        s
    }

    /// The RIHS01 type hash: `RIHS01_` and the lowercase hex SHA-256 of
    /// [`hashed_description`](Self::hashed_description).
    pub fn type_hash(&self) -> String {
        let digest = Sha256::digest(self.hashed_description().as_bytes());
        let mut s = String::with_capacity(7 + 64);
        s.push_str("RIHS01_");
        for b in digest {
            s.push_str(&format!("{b:02x}"));
        }
        s
    }

    /// The `.msg` text of this type's own fields (`float64 x`, `geometry_msgs/Vector3 linear`,
    /// `float64[36] covariance`, `string[] name`).
    pub fn msg_text(&self) -> String {
        let mut s = String::new();
        for f in self.fields {
            let base = match f.base {
                Base::Int32 => "int32".to_owned(),
                Base::Uint32 => "uint32".to_owned(),
                Base::Float64 => "float64".to_owned(),
                Base::String => "string".to_owned(),
                Base::Nested(t) => format!("{}/{}", t.package, t.name),
            };
            let shape = match f.shape {
                Shape::One => String::new(),
                Shape::Array(n) => format!("[{n}]"),
                Shape::Sequence => "[]".to_owned(),
            };
            s.push_str(&format!("{base}{shape} {}\n", f.name));
        }
        s
    }

    /// The MCAP `ros2msg` schema: this type's `.msg` text, then each referenced type's after
    /// a line of 80 `=` and `MSG: package/Name` (the form rosbag2 writes and Foxglove and the
    /// `mcap-ros2-support` readers parse).
    pub fn ros2msg_schema(&self) -> String {
        let mut s = self.msg_text();
        for t in self.referenced() {
            s.push_str(&"=".repeat(80));
            s.push_str(&format!("\nMSG: {}/{}\n", t.package, t.name));
            s.push_str(&t.msg_text());
        }
        s
    }
}

fn nested_of(t: &TypeDef) -> Vec<&'static TypeDef> {
    t.fields
        .iter()
        .filter_map(|f| match f.base {
            Base::Nested(n) => Some(n),
            _ => None,
        })
        .collect()
}

fn individual(t: &TypeDef, s: &mut String) {
    s.push_str(&format!(
        "{{\"type_name\": \"{}\", \"fields\": [",
        t.full_name()
    ));
    for (i, f) in t.fields.iter().enumerate() {
        if i > 0 {
            s.push_str(", ");
        }
        let (base_id, nested) = match f.base {
            Base::Int32 => (field_type::INT32, String::new()),
            Base::Uint32 => (field_type::UINT32, String::new()),
            Base::Float64 => (field_type::DOUBLE, String::new()),
            Base::String => (field_type::STRING, String::new()),
            Base::Nested(n) => (field_type::NESTED_TYPE, n.full_name()),
        };
        let (type_id, capacity) = match f.shape {
            Shape::One => (base_id, 0),
            Shape::Array(n) => (base_id + field_type::ARRAY_OFFSET, n),
            Shape::Sequence => (base_id + field_type::UNBOUNDED_SEQUENCE_OFFSET, 0),
        };
        s.push_str(&format!(
            "{{\"name\": \"{}\", \"type\": {{\"type_id\": {type_id}, \"capacity\": {capacity}, \
             \"string_capacity\": 0, \"nested_type_name\": \"{nested}\"}}}}",
            f.name
        ));
    }
    s.push_str("]}");
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The published hashes: each also appears in sources outside this project (ros-z's
    /// hash regression tests and docs, `ros2 topic info -v` output, rmw_zenoh key
    /// expressions captured from a Jazzy system; docs/ROS2.md lists them).
    #[test]
    fn type_hashes_match_the_ones_ros2_jazzy_publishes() {
        let published = [
            (
                &TWIST,
                "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a",
            ),
            (
                &TWIST_STAMPED,
                "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64",
            ),
            (
                &WRENCH_STAMPED,
                "RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77",
            ),
            (
                &ODOMETRY,
                "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
            ),
            (
                &JOINT_STATE,
                "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
            ),
            (
                &TF_MESSAGE,
                "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
            ),
            (
                &HEADER,
                "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01",
            ),
            (
                &TIME,
                "RIHS01_b106235e25a4c5ed35098aa0a61a3ee9c9b18d197f398b0e4206cea9acf9c197",
            ),
        ];
        for (t, hash) in published {
            assert_eq!(t.type_hash(), hash, "{}", t.full_name());
        }
    }

    #[test]
    fn the_hashed_json_is_rosidls_form() {
        // rosidl's own JSON for Twist (json.dumps, separators ", " and ": ").
        let twist = concat!(
            r#"{"type_description": {"type_name": "geometry_msgs/msg/Twist", "fields": ["#,
            r#"{"name": "linear", "type": {"type_id": 1, "capacity": 0, "string_capacity": 0, "nested_type_name": "geometry_msgs/msg/Vector3"}}, "#,
            r#"{"name": "angular", "type": {"type_id": 1, "capacity": 0, "string_capacity": 0, "nested_type_name": "geometry_msgs/msg/Vector3"}}]}, "#,
            r#""referenced_type_descriptions": [{"type_name": "geometry_msgs/msg/Vector3", "fields": ["#,
            r#"{"name": "x", "type": {"type_id": 11, "capacity": 0, "string_capacity": 0, "nested_type_name": ""}}, "#,
            r#"{"name": "y", "type": {"type_id": 11, "capacity": 0, "string_capacity": 0, "nested_type_name": ""}}, "#,
            r#"{"name": "z", "type": {"type_id": 11, "capacity": 0, "string_capacity": 0, "nested_type_name": ""}}]}]}"#
        );
        assert_eq!(TWIST.hashed_description(), twist);
        assert_eq!(TWIST.dds_name(), "geometry_msgs::msg::dds_::Twist_");
    }

    #[test]
    fn names_need_no_json_escaping_and_references_are_complete() {
        for t in ALL {
            for f in t.fields {
                assert!(
                    !f.name.is_empty()
                        && f.name
                            .bytes()
                            .all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_'),
                    "{}.{}",
                    t.name,
                    f.name
                );
            }
            for r in t.referenced() {
                assert!(ALL.iter().any(|a| std::ptr::eq(*a, r)), "{}", r.name);
            }
        }
        let odom: Vec<String> = ODOMETRY
            .referenced()
            .iter()
            .map(|t| t.full_name())
            .collect();
        assert_eq!(
            odom,
            [
                "builtin_interfaces/msg/Time",
                "geometry_msgs/msg/Point",
                "geometry_msgs/msg/Pose",
                "geometry_msgs/msg/PoseWithCovariance",
                "geometry_msgs/msg/Quaternion",
                "geometry_msgs/msg/Twist",
                "geometry_msgs/msg/TwistWithCovariance",
                "geometry_msgs/msg/Vector3",
                "std_msgs/msg/Header",
            ]
        );
    }

    #[test]
    fn the_ros2msg_schema_holds_every_referenced_definition() {
        let s = TWIST_STAMPED.ros2msg_schema();
        assert!(s.starts_with("std_msgs/Header header\ngeometry_msgs/Twist twist\n"));
        for t in TWIST_STAMPED.referenced() {
            assert!(s.contains(&format!("\nMSG: {}/{}\n", t.package, t.name)));
        }
        assert!(s.contains("MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"));
        assert!(
            ODOMETRY
                .ros2msg_schema()
                .contains("float64[36] covariance\n")
        );
        assert!(JOINT_STATE.msg_text().contains("string[] name\n"));
    }
}

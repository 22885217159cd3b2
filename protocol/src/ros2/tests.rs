//! Golden bytes and a schema walk: every payload is checked against bytes written out by
//! hand from the `.msg` definitions (and, for `TFMessage`, against the example message of
//! Foxglove's `mcap_ros2` CDR tests), and walked field by field by [`types`] alone.

use super::cdr::{CdrReader, ENCAPSULATION_LE};
use super::convert;
use super::msgs::*;
use super::types::{self, Base, Shape, TypeDef};
use crate::Header as HgHeader;
use crate::msg::{self as hg, ArmSide, CmdSource};
use crate::name::NodeName;

fn hex(s: &str) -> Vec<u8> {
    let s: String = s.split_whitespace().collect();
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16).unwrap())
        .collect()
}

fn le(v: f64) -> String {
    v.to_le_bytes().iter().map(|b| format!("{b:02x}")).collect()
}

/// Reads `payload` by the type description alone; returns the number of leaf values read.
fn walk(ty: &TypeDef, payload: &[u8]) -> usize {
    fn fields(ty: &TypeDef, r: &mut CdrReader<'_>) -> usize {
        let mut n = 0;
        for f in ty.fields {
            let count = match f.shape {
                Shape::One => 1,
                Shape::Array(k) => k as usize,
                Shape::Sequence => r.count(f.name, 0).unwrap(),
            };
            for _ in 0..count {
                n += match f.base {
                    Base::Int32 => r.i32(f.name).map(|_| 1).unwrap(),
                    Base::Uint32 => r.u32(f.name).map(|_| 1).unwrap(),
                    Base::Float64 => r.f64(f.name).map(|_| 1).unwrap(),
                    Base::String => r.string(f.name).map(|_| 1).unwrap(),
                    Base::Nested(t) => fields(t, r),
                };
            }
        }
        n
    }
    let mut r = CdrReader::new(payload).unwrap();
    let n = fields(ty, &mut r);
    r.finish().unwrap();
    n
}

fn check<M: RosMessage + PartialEq + std::fmt::Debug>(m: &M, golden: &str, leaves: usize) {
    let bytes = m.to_cdr();
    assert_eq!(bytes, hex(golden), "{} bytes", M::TYPE.full_name());
    assert_eq!(walk(M::TYPE, &bytes), leaves, "{}", M::TYPE.full_name());
    assert_eq!(&M::from_cdr(&bytes).unwrap(), m);
    for cut in 0..bytes.len() {
        assert!(M::from_cdr(&bytes[..cut]).is_err(), "prefix {cut} accepted");
    }
}

fn stamp(sec: i32, nanosec: u32, frame: &str) -> Header {
    Header {
        stamp: Time { sec, nanosec },
        frame_id: frame.into(),
    }
}

#[test]
fn tf_message_matches_the_foxglove_mcap_ros2_example() {
    // tf2_msgs/TFMessage from mcap_ros2's CDR reader tests (one transform base_link → radar).
    let golden = concat!(
        "0001000001000000cce0d158f08cf9060a000000626173655f6c696e6b0000000600000072616461",
        "72000000ae47e17a14ae0e4000000000000000000000000000000000000000000000000000000000",
        "000000000000000000000000000000000000f03f"
    );
    let m = TfMessage {
        transforms: vec![TransformStamped {
            header: stamp(1_490_149_580, 117_017_840, "base_link"),
            child_frame_id: "radar".into(),
            translation: Vector3 {
                x: 3.835,
                y: 0.0,
                z: 0.0,
            },
            rotation: Quaternion::default(),
        }],
    };
    // 1 count... : stamp 2 + frame 1 + child 1 + 3 + 4 = 11 leaves.
    check(&m, golden, 11);
}

#[test]
fn twist_and_twist_stamped_golden_bytes() {
    let t = Twist {
        linear: Vector3 {
            x: 1.0,
            y: 0.0,
            z: 0.0,
        },
        angular: Vector3 {
            x: 0.0,
            y: 0.0,
            z: 0.5,
        },
    };
    let body = format!(
        "{}{}{}{}{}{}",
        le(1.0),
        le(0.0),
        le(0.0),
        le(0.0),
        le(0.0),
        le(0.5)
    );
    check(&t, &format!("00010000{body}"), 6);
    let ts = TwistStamped {
        header: stamp(1, 2, "base_link"),
        twist: t,
    };
    // sec, nanosec, "base_link\0" (len 10), 2 bytes of padding to the first double.
    check(
        &ts,
        &format!("00010000 01000000 02000000 0a000000 626173655f6c696e6b00 0000 {body}"),
        9,
    );
}

#[test]
fn joint_state_golden_bytes() {
    let m = JointState {
        header: stamp(0, 0, ""),
        name: vec!["j1".into(), "j2".into()],
        position: vec![0.1, 0.2],
        velocity: vec![],
        effort: vec![-1.5],
    };
    // stamp, frame "" (len 1 + NUL, 3 pad), 2 names ("j1\0" + 1 pad each), positions (count
    // ending at body offset 40, so no pad, 2 doubles), an empty velocity (count only), effort
    // (count ending at 64, 1 double).
    let golden = format!(
        "00010000 00000000 00000000 01000000 00 000000 02000000 03000000 6a3100 00 \
         03000000 6a3200 00 02000000 {} {} 00000000 01000000 {}",
        le(0.1),
        le(0.2),
        le(-1.5)
    );
    check(&m, &golden, 2 + 1 + 2 + 2 + 1);
}

#[test]
fn wrench_stamped_and_odometry_golden_bytes() {
    let w = WrenchStamped {
        header: stamp(3, 4, "base_link"),
        force: Vector3 {
            x: 10.0,
            y: -2.0,
            z: 0.5,
        },
        torque: Vector3 {
            x: 0.0,
            y: 1.0,
            z: -3.0,
        },
    };
    let six: String = [10.0, -2.0, 0.5, 0.0, 1.0, -3.0].map(le).concat();
    check(
        &w,
        &format!("00010000 03000000 04000000 0a000000 626173655f6c696e6b00 0000 {six}"),
        9,
    );
    let mut pose_cov = [0.0; 36];
    pose_cov[0] = 0.01;
    let o = Odometry {
        header: stamp(5, 6, "odom"),
        child_frame_id: "base_link".into(),
        position: Vector3 {
            x: 1.0,
            y: 2.0,
            z: 0.0,
        },
        orientation: Quaternion::from_yaw(std::f64::consts::FRAC_PI_2),
        pose_covariance: pose_cov,
        twist: Twist::default(),
        twist_covariance: [0.0; 36],
    };
    let q = Quaternion::from_yaw(std::f64::consts::FRAC_PI_2);
    // "odom\0" (len 5) → body offset 17, 3 pad; "base_link\0" at 20 → 34, 6 pad to 40.
    let golden = format!(
        "00010000 05000000 06000000 05000000 6f646f6d00 000000 0a000000 626173655f6c696e6b00 \
         000000000000 {}{}{} {}{}{}{} {} {} {} {}",
        le(1.0),
        le(2.0),
        le(0.0),
        le(q.x),
        le(q.y),
        le(q.z),
        le(q.w),
        le(0.01),
        le(0.0).repeat(35),
        le(0.0).repeat(6),
        le(0.0).repeat(36)
    );
    check(&o, &golden, 2 + 1 + 1 + 3 + 4 + 36 + 6 + 36);
}

#[test]
fn every_type_round_trips_through_its_own_description() {
    // The walk reads by `types` alone: a struct whose field count or field types drift from
    // its description fails here even where no golden bytes exist (the field order and the
    // values are pinned by the golden bytes above).
    assert_eq!(walk(&types::TIME, &Time { sec: 1, nanosec: 2 }.to_cdr()), 2);
    assert_eq!(walk(&types::HEADER, &Header::default().to_cdr()), 3);
    assert_eq!(walk(&types::QUATERNION, &Quaternion::default().to_cdr()), 4);
    assert_eq!(walk(&types::VECTOR3, &Vector3::default().to_cdr()), 3);
    let empty: &[u8] = &ENCAPSULATION_LE;
    assert!(Twist::from_cdr(empty).is_err());
    // A string of length 0 (no NUL) is the empty string, as Fast-CDR reads it.
    let mut p = ENCAPSULATION_LE.to_vec();
    p.extend_from_slice(&[0; 12]);
    assert_eq!(Header::from_cdr(&p).unwrap(), Header::default());
    // Stamps past 2038 saturate whole.
    assert_eq!(
        Time::from_ns(u64::MAX),
        Time {
            sec: i32::MAX,
            nanosec: 999_999_999
        }
    );
}

fn base_state(x: f64, y: f64, yaw: f64) -> hg::BaseState {
    hg::BaseState {
        header: HgHeader::new(NodeName::new("base").unwrap(), 7, 12_500_000_001),
        pose: hg::Pose2 {
            x_m: x,
            y_m: y,
            yaw_rad: yaw,
        },
        twist: hg::Twist2 {
            x_mps: 0.3,
            y_mps: -0.1,
            yaw_radps: 0.2,
        },
        wheels: hg::Wheels::new(),
        mode: hg::SteeringMode::Driving,
        reorientation_count: 0,
        active_source: Some(CmdSource::Guide),
        estop_latched: false,
        odometry: Some(hg::OdometryStatus::Tracking),
        wheel_fault: None,
    }
}

/// Rotates `v` by the unit quaternion `q` (q v q*), written out from the Hamilton product.
fn rotate(q: Quaternion, v: [f64; 3]) -> [f64; 3] {
    let (w, x, y, z) = (q.w, q.x, q.y, q.z);
    let (vx, vy, vz) = (v[0], v[1], v[2]);
    // t = 2 (q_vec × v); v' = v + w t + q_vec × t
    let t = [
        2.0 * (y * vz - z * vy),
        2.0 * (z * vx - x * vz),
        2.0 * (x * vy - y * vx),
    ];
    [
        vx + w * t[0] + (y * t[2] - z * t[1]),
        vy + w * t[1] + (z * t[0] - x * t[2]),
        vz + w * t[2] + (x * t[1] - y * t[0]),
    ]
}

#[test]
fn the_base_state_becomes_odometry_a_twist_and_a_transform_that_agree() {
    let frames = convert::Frames::default();
    let yaw = 2.5_f64;
    let s = base_state(1.5, -0.25, yaw);
    let o = convert::odometry(&s, &frames);
    assert_eq!(o.header.frame_id, "odom");
    assert_eq!(o.child_frame_id, "base_link");
    assert_eq!(
        o.header.stamp,
        Time {
            sec: 12,
            nanosec: 500_000_001
        }
    );
    // The orientation turns the base's x axis to (cos yaw, sin yaw): the rigid-body pose.
    let ex = rotate(o.orientation, [1.0, 0.0, 0.0]);
    assert!((ex[0] - yaw.cos()).abs() < 1e-12 && (ex[1] - yaw.sin()).abs() < 1e-12);
    assert!(ex[2].abs() < 1e-12);
    assert_eq!((o.twist.linear.x, o.twist.linear.y), (0.3, -0.1));
    assert_eq!(o.twist.angular.z, 0.2);
    let tf = convert::tf(&s, &frames);
    assert_eq!(tf.transforms.len(), 1);
    let t = &tf.transforms[0];
    assert_eq!((t.translation.x, t.translation.y), (1.5, -0.25));
    assert_eq!(t.rotation, o.orientation);
    let ts = convert::twist_stamped(&s, &frames);
    assert_eq!(ts.header.frame_id, "base_link");
    assert_eq!(ts.twist, o.twist);
    assert!(convert::Frames::new("/odom", "base_link").is_err());
    assert!(convert::Frames::new("odom", "").is_err());
    assert!(convert::Frames::new("irl1/odom", "irl1/base_link").is_ok());
}

#[test]
fn a_hand_force_becomes_its_wrench_about_the_base_origin() {
    let w = hg::ArmWrench {
        header: HgHeader::new(NodeName::new("guide").unwrap(), 1, 5),
        side: ArmSide::Left,
        force_base_n: [10.0, 0.0, 0.0],
        torque_base_z_nm: -3.0,
        f_a_base_n: [10.0, 0.0, 0.0],
        f_s_base_n: [0.0; 3],
        hand_in_base_m: [0.5, 0.3, 0.2],
        shoulder_tilt_rad: 0.0,
        pan_torque_nm: 0.0,
        mode: hg::EstimatorMode::Exact,
        valid: true,
    };
    let r = convert::wrench(&w, &convert::Frames::default());
    // 10 N forward at (0.5, 0.3, 0.2): moment (0, 0.2·10, −0.3·10), and its z is the
    // estimate's own torque about the base z axis.
    assert_eq!((r.torque.x, r.torque.y, r.torque.z), (0.0, 2.0, -3.0));
    assert_eq!(r.torque.z, w.torque_base_z_nm);
    assert_eq!(r.force.x, 10.0);
}

#[test]
fn joint_states_carry_the_description_names_and_refuse_a_count_mismatch() {
    let js = hg::JointState {
        header: HgHeader::new(NodeName::new("arm").unwrap(), 1, 1_000),
        side: ArmSide::Right,
        position_rad: hg::joint_values(&[0.1, 0.2, 0.3, 0.4]).unwrap(),
        velocity_radps: hg::joint_values(&[0.0; 4]).unwrap(),
        torque_nm: hg::joint_values(&[1.0, 2.0, 3.0, 4.0]).unwrap(),
    };
    let names: Vec<String> = ["pan", "tilt", "roll", "elbow"]
        .map(|n| format!("right_{n}"))
        .to_vec();
    let r = convert::joint_state(&js, &names).unwrap();
    assert_eq!(r.name, names);
    assert_eq!(r.position, vec![0.1, 0.2, 0.3, 0.4]);
    assert_eq!(r.effort, vec![1.0, 2.0, 3.0, 4.0]);
    assert!(convert::joint_state(&js, &names[..3]).is_err());
}

#[test]
fn cmd_vel_takes_the_planar_part_and_refuses_the_rest() {
    let h = || HgHeader::new(NodeName::new("ros2").unwrap(), 1, 10);
    let mut t = Twist::default();
    t.linear.x = 0.4;
    t.linear.y = -0.1;
    t.angular.z = 0.3;
    let c = convert::cmd_vel(&t, CmdSource::Nav, h()).unwrap();
    assert_eq!(
        (c.x_mps, c.y_mps, c.yaw_radps, c.source),
        (0.4, -0.1, 0.3, CmdSource::Nav)
    );
    let mut bad = t;
    bad.angular.x = 0.1;
    assert!(convert::cmd_vel(&bad, CmdSource::Nav, h()).is_err());
    let mut nan = t;
    nan.linear.x = f64::NAN;
    assert!(convert::cmd_vel(&nan, CmdSource::Nav, h()).is_err());
    let mut fast = t;
    fast.linear.x = 1e6;
    assert!(convert::cmd_vel(&fast, CmdSource::Nav, h()).is_err());
}

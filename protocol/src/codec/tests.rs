//! Codec tests: round trips of every message, hostile inputs, and one targeted input per
//! error kind.

use std::collections::BTreeMap;

use proptest::prelude::*;
use serde::Serialize;

use super::*;
use crate::msg::arbitrary;
use crate::msg::*;
use crate::name::NodeName;
use crate::validate::ValidationError;

/// CBOR of anything, bypassing validation (to build bad inputs).
fn raw<T: Serialize>(v: &T) -> Vec<u8> {
    cbor4ii::serde::to_vec(Vec::new(), v).unwrap()
}

fn cmd(x_mps: f64) -> CmdVel {
    CmdVel {
        header: Header::new(NodeName::new("guide").unwrap(), 7, 1_000),
        source: CmdSource::Guide,
        x_mps,
        y_mps: 0.0,
        yaw_radps: -0.25,
    }
}

/// Round trip, every truncation refused, and the map keys are the Rust field names.
fn check_wire<M: Message + PartialEq + std::fmt::Debug>(msg: &M) {
    let bytes = encode(msg).unwrap();
    assert_eq!(&decode::<M>(&bytes).unwrap(), msg);
    for cut in 0..bytes.len() {
        assert!(
            decode::<M>(&bytes[..cut]).is_err(),
            "{} cut at {cut}",
            M::KIND
        );
    }
    let mut longer = bytes.clone();
    longer.push(0);
    assert!(matches!(
        decode::<M>(&longer),
        Err(DecodeError::Malformed(_))
    ));
    let keys: BTreeMap<String, serde::de::IgnoredAny> = cbor4ii::serde::from_slice(&bytes).unwrap();
    assert!(keys.contains_key("header"));
    assert_eq!(decode_header(&bytes).unwrap(), *msg.header());
}

macro_rules! round_trips {
    ($($name:ident: $strategy:expr;)*) => {
        proptest! {
            #![proptest_config(ProptestConfig::with_cases(48))]
            $(
                #[test]
                fn $name(msg in $strategy) {
                    check_wire(&msg);
                }
            )*
        }
    };
}

round_trips! {
    round_trip_joint_state: arbitrary::joint_state();
    round_trip_arm_wrench: arbitrary::arm_wrench();
    round_trip_cmd_vel: arbitrary::cmd_vel();
    round_trip_base_state: arbitrary::base_state();
    round_trip_estop: arbitrary::estop();
    round_trip_diagnostics: arbitrary::diagnostics();
    round_trip_param_set: arbitrary::param_set();
    round_trip_param_reply: arbitrary::param_reply();
    round_trip_sim_clock: arbitrary::sim_clock();
    round_trip_sim_truth: arbitrary::sim_truth();
    round_trip_sim_gamepad: arbitrary::sim_gamepad();
    round_trip_can_frames: arbitrary::can_frames();
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
        prop_assert!(decode::<CmdVel>(&bytes).is_err());
        prop_assert!(decode::<BaseState>(&bytes).is_err());
        prop_assert!(decode::<CanFrames>(&bytes).is_err());
        let _ = decode_header(&bytes);
        let _ = peek_schema(&bytes);
    }

    #[test]
    fn corrupted_bytes_never_panic(msg in arbitrary::base_state(), at in any::<usize>(), b in any::<u8>()) {
        let mut bytes = encode(&msg).unwrap();
        let i = at % bytes.len();
        bytes[i] = b;
        let _ = decode::<BaseState>(&bytes);
        let _ = decode::<JointState>(&bytes);
    }
}

#[test]
fn oversize_is_refused_before_parsing() {
    let bytes = vec![0xff; MAX_PAYLOAD_BYTES + 1];
    assert_eq!(
        decode::<CmdVel>(&bytes),
        Err(DecodeError::TooLarge {
            len: MAX_PAYLOAD_BYTES + 1,
            max: MAX_PAYLOAD_BYTES
        })
    );
    assert_eq!(
        decode::<CmdVel>(&bytes).unwrap_err().counter_name(),
        diag::names::RX_OVERSIZE
    );
}

/// The wire bounds keep every valid message under the payload limit, so a sender never
/// meets [`EncodeError::TooLarge`] with a message that passes validation.
#[test]
fn largest_valid_messages_fit() {
    let h = || Header::new(NodeName::new(&"n".repeat(32)).unwrap(), u64::MAX, u64::MAX);
    let name = |i: usize, c: &str| format!("{i:03}.{}", c.repeat(60));
    let d = Diagnostics {
        header: h(),
        uptime_s: 0.0,
        counters: (0..bounds::MAX_METRICS)
            .map(|i| Counter {
                name: name(i, "c"),
                value: u64::MAX,
            })
            .collect(),
        gauges: (0..bounds::MAX_METRICS)
            .map(|i| Gauge {
                name: name(i, "g"),
                value: 1.0,
            })
            .collect(),
    };
    let frame =
        crate::can::CanFrame::new(crate::can::CanId::new(0x7FF).unwrap(), &[0xFF; 8]).unwrap();
    let f = CanFrames {
        header: h(),
        bus: crate::name::BusName::new(&"b".repeat(32)).unwrap(),
        frames: vec![
            StampedCanFrame {
                stamp_ns: u64::MAX,
                frame
            };
            bounds::MAX_CAN_FRAMES
        ],
    };
    let t = SimTruth {
        header: h(),
        pose: Pose2::default(),
        twist: Twist2::default(),
        applied_force_base_n: Sided {
            left: Some([1.0; 3]),
            right: Some([1.0; 3]),
        },
        guide_xy_m: Some([1.0; 2]),
        min_clearance_m: 1.0,
        collision: false,
        walls: vec![WallSegment::default(); bounds::MAX_WALLS],
    };
    for len in [
        encode(&d).unwrap().len(),
        encode(&f).unwrap().len(),
        encode(&t).unwrap().len(),
    ] {
        assert!(len <= MAX_PAYLOAD_BYTES, "{len}");
    }
}

#[test]
fn other_schema_is_reported_even_when_the_rest_would_not_parse() {
    let mut m = cmd(0.1);
    m.header.schema = 2;
    let bytes = raw(&m);
    assert_eq!(
        decode::<CmdVel>(&bytes),
        Err(DecodeError::UnknownSchema { found: 2 })
    );
    // Cut just after the schema: the rest of the header and the body are missing.
    let cut = bytes
        .windows(7)
        .position(|w| w == b"schema\x02")
        .map(|p| p + 7)
        .unwrap();
    assert_eq!(
        decode::<CmdVel>(&bytes[..cut]),
        Err(DecodeError::UnknownSchema { found: 2 })
    );
    // A body of a future version with entirely different fields.
    #[derive(Serialize)]
    struct Future {
        header: Schema,
        speed: &'static str,
    }
    #[derive(Serialize)]
    struct Schema {
        schema: u16,
    }
    let future = raw(&Future {
        header: Schema { schema: 9 },
        speed: "fast",
    });
    assert_eq!(
        decode::<BaseState>(&future),
        Err(DecodeError::UnknownSchema { found: 9 })
    );
    assert_eq!(peek_schema(&future), Ok(9));
}

#[test]
fn nan_and_infinity_are_non_finite() {
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let bytes = raw(&cmd(bad));
        assert_eq!(
            decode::<CmdVel>(&bytes),
            Err(DecodeError::Invalid(ValidationError::NonFinite {
                field: "x_mps".into()
            }))
        );
        assert!(matches!(encode(&cmd(bad)), Err(EncodeError::Invalid(_))));
    }
}

#[test]
fn nested_nan_names_the_field() {
    let mut b = arbitrary_base_state();
    b.wheels[1].speed_cmd_mps = f64::NAN;
    let e = decode::<BaseState>(&raw(&b)).unwrap_err();
    assert_eq!(
        e,
        DecodeError::Invalid(ValidationError::NonFinite {
            field: "wheels[1].speed_cmd_mps".into()
        })
    );
    assert_eq!(e.counter_name(), diag::names::RX_INVALID);
}

fn arbitrary_base_state() -> BaseState {
    BaseState {
        header: Header::new(NodeName::new("base").unwrap(), 0, 0),
        pose: Pose2::default(),
        twist: Twist2::default(),
        wheels: [WheelState::default(); 4].into_iter().collect(),
        mode: SteeringMode::Stopped,
        reorientation_count: 0,
        active_source: None,
        estop_latched: false,
        odometry: Some(OdometryStatus::Tracking),
        wheel_fault: None,
    }
}

/// A base state from a sender that predates `odometry` and `wheel_fault` (docs/PROTOCOL.md
/// "Versioning": adding an `Option` field keeps the schema) decodes, the new fields unknown;
/// a bad node id in a reported wheel fault is refused by name.
#[test]
fn base_state_without_the_later_fields_decodes_and_a_bad_fault_node_is_refused() {
    let mut m: BTreeMap<String, cbor4ii::core::Value> =
        cbor4ii::serde::from_slice(&encode(&arbitrary_base_state()).unwrap()).unwrap();
    m.remove("odometry");
    m.remove("wheel_fault");
    let old = decode::<BaseState>(&raw(&m)).unwrap();
    assert_eq!(old.odometry, None);
    assert_eq!(old.wheel_fault, None);

    let mut bad = arbitrary_base_state();
    bad.wheel_fault = Some(WheelFaultState {
        kind: WheelFaultKind::Missing,
        can_node: Some(0),
    });
    let e = decode::<BaseState>(&raw(&bad)).unwrap_err();
    assert!(
        matches!(&e, DecodeError::Invalid(v) if v.field() == "wheel_fault.can_node"),
        "{e:?}"
    );
}

#[test]
fn out_of_range_carries_value_and_bounds() {
    let e = decode::<CmdVel>(&raw(&cmd(12.0))).unwrap_err();
    assert_eq!(
        e,
        DecodeError::Invalid(ValidationError::OutOfRange {
            field: "x_mps".into(),
            value: 12.0,
            min: -10.0,
            max: 10.0
        })
    );
}

#[test]
fn wrong_type_and_shape_are_malformed() {
    #[derive(Serialize)]
    struct WrongType {
        header: Header,
        source: &'static str,
        x_mps: &'static str,
        y_mps: f64,
        yaw_radps: f64,
    }
    let m = cmd(0.0);
    let wrong = raw(&WrongType {
        header: m.header.clone(),
        source: "guide",
        x_mps: "fast",
        y_mps: 0.0,
        yaw_radps: 0.0,
    });
    let e = decode::<CmdVel>(&wrong).unwrap_err();
    assert!(matches!(e, DecodeError::Malformed(_)), "{e}");
    assert_eq!(e.counter_name(), diag::names::RX_MALFORMED);

    // An unknown enum string.
    let unknown = raw(&WrongType {
        header: m.header.clone(),
        source: "estop",
        x_mps: "0",
        y_mps: 0.0,
        yaw_radps: 0.0,
    });
    assert!(matches!(
        decode::<CmdVel>(&unknown),
        Err(DecodeError::Malformed(_))
    ));

    // A CmdVel decoded as a BaseState misses fields.
    assert!(matches!(
        decode::<BaseState>(&encode(&m).unwrap()),
        Err(DecodeError::Malformed(_))
    ));

    // Not a map at all, or a map without a header.
    assert!(matches!(
        decode::<CmdVel>(&raw(&[1u8, 2, 3])),
        Err(DecodeError::Malformed(_))
    ));
    assert!(matches!(
        decode::<CmdVel>(&raw(&BTreeMap::from([("x_mps", 1.0)]))),
        Err(DecodeError::Malformed(_))
    ));
}

#[test]
fn invalid_names_inside_are_malformed() {
    #[derive(Serialize)]
    struct BadHeader {
        schema: u16,
        source: &'static str,
        seq: u64,
        stamp_ns: u64,
    }
    #[derive(Serialize)]
    struct Clock {
        header: BadHeader,
        sim_time_ns: u64,
    }
    let bytes = raw(&Clock {
        header: BadHeader {
            schema: SCHEMA_VERSION,
            source: "a/b",
            seq: 0,
            stamp_ns: 0,
        },
        sim_time_ns: 0,
    });
    assert!(matches!(
        decode::<SimClock>(&bytes),
        Err(DecodeError::Malformed(_))
    ));
}

#[test]
fn can_frame_with_too_many_bytes_is_malformed() {
    #[derive(Serialize)]
    struct Frame {
        id: u16,
        #[serde(with = "bytes9")]
        data: [u8; 9],
    }
    mod bytes9 {
        pub fn serialize<S: serde::Serializer>(v: &[u8; 9], s: S) -> Result<S::Ok, S::Error> {
            s.serialize_bytes(v)
        }
    }
    #[derive(Serialize)]
    struct Stamped {
        stamp_ns: u64,
        frame: Frame,
    }
    #[derive(Serialize)]
    struct Frames {
        header: Header,
        bus: &'static str,
        frames: Vec<Stamped>,
    }
    let bytes = raw(&Frames {
        header: Header::new(NodeName::new("sim").unwrap(), 0, 0),
        bus: "can0",
        frames: vec![Stamped {
            stamp_ns: 0,
            frame: Frame {
                id: 0x100,
                data: [0; 9],
            },
        }],
    });
    assert!(matches!(
        decode::<CanFrames>(&bytes),
        Err(DecodeError::Malformed(_))
    ));
}

#[test]
fn length_rules() {
    let mut j = JointState {
        header: Header::new(NodeName::new("arm").unwrap(), 0, 0),
        side: ArmSide::Left,
        position_rad: joint_values(&[0.0; 4]).unwrap(),
        velocity_radps: joint_values(&[0.0; 4]).unwrap(),
        torque_nm: joint_values(&[0.0; 3]).unwrap(),
    };
    assert!(matches!(
        decode::<JointState>(&raw(&j)),
        Err(DecodeError::Invalid(ValidationError::Invalid { .. }))
    ));
    // More joints than a joint state holds: refused while decoding, never truncated.
    #[derive(Serialize)]
    struct Wide {
        header: Header,
        side: ArmSide,
        position_rad: Vec<f64>,
        velocity_radps: Vec<f64>,
        torque_nm: Vec<f64>,
    }
    let n = crate::msg::bounds::MAX_JOINTS;
    let wide = |joints: usize| Wide {
        header: j.header.clone(),
        side: ArmSide::Left,
        position_rad: vec![0.0; joints],
        velocity_radps: vec![0.0; joints],
        torque_nm: vec![0.0; joints],
    };
    let ok = decode::<JointState>(&raw(&wide(n))).unwrap();
    assert_eq!(ok.position_rad.len(), n);
    match decode::<JointState>(&raw(&wide(n + 1))) {
        Err(DecodeError::Malformed(m)) => assert!(m.contains("length"), "{m}"),
        other => panic!("{} joints: {other:?}", n + 1),
    }
    j.position_rad.clear();
    j.velocity_radps.clear();
    j.torque_nm.clear();
    assert!(matches!(
        decode::<JointState>(&raw(&j)),
        Err(DecodeError::Invalid(ValidationError::Length { .. }))
    ));
}

/// Pins the exact bytes of one message, so that docs/PROTOCOL.md's description (and any
/// client built from it) cannot drift from the implementation unnoticed.
#[test]
fn golden_cmd_vel() {
    let bytes = encode(&cmd(0.5)).unwrap();
    let hex: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
    assert_eq!(
        hex,
        concat!(
            "a5",                                     // map(5)
            "66686561646572",                         // "header"
            "a4",                                     // map(4)
            "66736368656d6101",                       // "schema": 1
            "66736f75726365656775696465",             // "source": "guide"
            "6373657107",                             // "seq": 7
            "687374616d705f6e731903e8",               // "stamp_ns": 1000
            "66736f75726365656775696465",             // "source": "guide"
            "65785f6d7073fb3fe0000000000000",         // "x_mps": 0.5
            "65795f6d7073fb0000000000000000",         // "y_mps": 0.0
            "697961775f7261647073fbbfd0000000000000", // "yaw_radps": -0.25
        )
    );
}

#[test]
fn enums_are_strings_matching_as_str() {
    for s in CmdSource::ALL {
        let bytes = raw(&s);
        let text: String = cbor4ii::serde::from_slice(&bytes).unwrap();
        assert_eq!(text, s.as_str());
    }
    let mode: String = cbor4ii::serde::from_slice(&raw(&SteeringMode::EStopped)).unwrap();
    assert_eq!(mode, "estopped");
    let v: BTreeMap<String, f64> =
        cbor4ii::serde::from_slice(&raw(&ParamValue::F64(0.03))).unwrap();
    assert_eq!(v.get("f64"), Some(&0.03));
}

/// Deep nesting in an ignored field hits the CBOR reader's depth limit, not the stack.
#[test]
fn deep_nesting_is_malformed_not_a_stack_overflow() {
    let mut top = vec![0xa1, 0x63, b'z', b'z', b'z'];
    top.extend(std::iter::repeat_n(0x81, 60_000));
    top.push(0x00);
    assert!(matches!(
        decode::<CmdVel>(&top),
        Err(DecodeError::Malformed(_))
    ));
    let mut in_header = vec![0xa1, 0x66];
    in_header.extend(b"header");
    in_header.extend([0xa1, 0x63, b'z', b'z', b'z']);
    in_header.extend(std::iter::repeat_n(0x81, 60_000));
    in_header.push(0x00);
    assert!(matches!(
        decode::<CmdVel>(&in_header),
        Err(DecodeError::Malformed(_))
    ));
    assert!(decode_header(&in_header).is_err());
}

//! Round trips of every IRL-1 frame layout and every way a frame can be refused.

use proptest::prelude::*;

use super::fixed::{self, SignedScale, UnsignedScale};
use super::*;

fn signed(s: SignedScale) -> impl Strategy<Value = f64> {
    -s.max()..=s.max()
}

fn unsigned(s: UnsignedScale) -> impl Strategy<Value = f64> {
    0.0..=s.max()
}

fn status() -> impl Strategy<Value = DeviceStatus> {
    (0..16u8).prop_map(|b| DeviceStatus::from_byte(b).unwrap())
}

fn node() -> impl Strategy<Value = NodeId> {
    (1..=NodeId::MAX).prop_map(|n| NodeId::new(n).unwrap())
}

fn close(a: f64, b: f64, s: f64) -> bool {
    (a - b).abs() <= s * (0.5 + 1e-9)
}

/// Encodes, decodes, and checks the node, id and length survive.
fn round_trip<F: DeviceFrame + std::fmt::Debug>(m: &F, n: NodeId) -> F {
    let frame = m.encode(n).unwrap();
    assert_eq!(frame.data().len(), F::LEN);
    assert_eq!(id::split_id(frame.id()), (F::FUNCTION as u8, n.get()));
    let (back_node, back) = F::decode(&frame).unwrap();
    assert_eq!(back_node, n);
    back
}

proptest! {
    #[test]
    fn joint_feedback_round_trip(
        n in node(),
        p in signed(fixed::JOINT_POSITION_RAD),
        v in signed(fixed::JOINT_VELOCITY_RADPS),
        t in signed(fixed::JOINT_TORQUE_NM),
        status in status(),
    ) {
        let m = JointFeedback { position_rad: p, velocity_radps: v, torque_nm: t, status };
        let b = round_trip(&m, n);
        prop_assert!(close(b.position_rad, p, fixed::JOINT_POSITION_RAD.resolution));
        prop_assert!(close(b.velocity_radps, v, fixed::JOINT_VELOCITY_RADPS.resolution));
        prop_assert!(close(b.torque_nm, t, fixed::JOINT_TORQUE_NM.resolution));
        prop_assert_eq!(b.status, status);
        prop_assert_eq!(decode_any(&m.encode(n).unwrap()).unwrap(), AnyFrame::JointFeedback(n, b));
    }

    #[test]
    fn joint_command_round_trip(n in node(), t in signed(fixed::JOINT_TORQUE_NM), enable in any::<bool>()) {
        let m = JointCommand { torque_nm: t, enable };
        let b = round_trip(&m, n);
        prop_assert!(close(b.torque_nm, t, fixed::JOINT_TORQUE_NM.resolution));
        prop_assert_eq!(b.enable, enable);
        prop_assert_eq!(decode_any(&m.encode(n).unwrap()).unwrap(), AnyFrame::JointCommand(n, b));
    }

    #[test]
    fn joint_gains_round_trip(
        n in node(),
        k in unsigned(fixed::STIFFNESS_NM_PER_RAD),
        d in unsigned(fixed::DAMPING_NMS_PER_RAD),
        r in signed(fixed::JOINT_POSITION_RAD),
    ) {
        let m = JointGains { stiffness_nm_per_rad: k, damping_nms_per_rad: d, reference_rad: r };
        let b = round_trip(&m, n);
        prop_assert!(close(b.stiffness_nm_per_rad, k, fixed::STIFFNESS_NM_PER_RAD.resolution));
        prop_assert!(close(b.damping_nms_per_rad, d, fixed::DAMPING_NMS_PER_RAD.resolution));
        prop_assert!(close(b.reference_rad, r, fixed::JOINT_POSITION_RAD.resolution));
        prop_assert_eq!(decode_any(&m.encode(n).unwrap()).unwrap(), AnyFrame::JointGains(n, b));
    }

    #[test]
    fn wheel_command_round_trip(
        n in node(),
        s in signed(fixed::STEER_RAD),
        v in signed(fixed::DRIVE_MPS),
        enable in any::<bool>(),
    ) {
        let m = WheelCommand { steer_rad: s, drive_mps: v, enable };
        let b = round_trip(&m, n);
        prop_assert!(close(b.steer_rad, s, fixed::STEER_RAD.resolution));
        prop_assert!(close(b.drive_mps, v, fixed::DRIVE_MPS.resolution));
        prop_assert_eq!(b.enable, enable);
        prop_assert_eq!(decode_any(&m.encode(n).unwrap()).unwrap(), AnyFrame::WheelCommand(n, b));
    }

    #[test]
    fn wheel_feedback_round_trip(
        n in node(),
        s in signed(fixed::STEER_RAD),
        v in signed(fixed::DRIVE_MPS),
        t in signed(fixed::STEER_TORQUE_NM),
        status in status(),
    ) {
        let m = WheelFeedback { steer_rad: s, drive_mps: v, steer_torque_nm: t, status };
        let b = round_trip(&m, n);
        prop_assert!(close(b.steer_rad, s, fixed::STEER_RAD.resolution));
        prop_assert!(close(b.drive_mps, v, fixed::DRIVE_MPS.resolution));
        prop_assert!(close(b.steer_torque_nm, t, fixed::STEER_TORQUE_NM.resolution));
        prop_assert_eq!(b.status, status);
        prop_assert_eq!(decode_any(&m.encode(n).unwrap()).unwrap(), AnyFrame::WheelFeedback(n, b));
    }

    #[test]
    fn heartbeat_round_trip(n in node(), state in 0..4u8, fault in 0..10u8, counter in any::<u8>()) {
        let frame = CanFrame::new(id::can_id(FunctionCode::Heartbeat, n), &[state, fault, counter]).unwrap();
        let (back_node, hb) = Heartbeat::decode(&frame).unwrap();
        prop_assert_eq!(back_node, n);
        prop_assert_eq!(hb.encode(n).unwrap(), frame);
        prop_assert_eq!(hb.counter, counter);
    }

    #[test]
    fn node_command_round_trip(action in 1..=3u8, target in 0..=NodeId::MAX) {
        let frame = CanFrame::new(id::NODE_COMMAND_ID, &[action, target]).unwrap();
        let c = NodeCommand::decode(&frame).unwrap();
        prop_assert_eq!(c.encode(), frame);
        prop_assert_eq!(decode_any(&frame).unwrap(), AnyFrame::NodeCommand(c));
    }

    /// Any frame at all decodes to a value or a typed error, never a panic.
    #[test]
    fn any_frame_never_panics(raw_id in 0..=CanId::MAX, data in proptest::collection::vec(any::<u8>(), 0..=8)) {
        let frame = CanFrame::new(CanId::new(raw_id).unwrap(), &data).unwrap();
        let _ = decode_any(&frame);
        let _ = JointFeedback::decode(&frame);
        let _ = NodeCommand::decode(&frame);
    }
}

#[test]
fn encode_refuses_non_finite_and_out_of_range_per_field() {
    let n = NodeId::new(1).unwrap();
    let ok = JointFeedback::default();
    for (field, set) in [
        (
            "position_rad",
            (|m: &mut JointFeedback, v| m.position_rad = v) as fn(&mut JointFeedback, f64),
        ),
        ("velocity_radps", |m, v| m.velocity_radps = v),
        ("torque_nm", |m, v| m.torque_nm = v),
    ] {
        let mut m = ok;
        set(&mut m, f64::NAN);
        assert_eq!(m.encode(n), Err(CanLayoutError::NonFinite { field }));
        set(&mut m, 1e6);
        assert!(
            matches!(m.encode(n), Err(CanLayoutError::OutOfRange { field: f, .. }) if f == field)
        );
    }
    let w = WheelCommand {
        steer_rad: 0.0,
        drive_mps: 4.0,
        enable: true,
    };
    assert!(matches!(
        w.encode(n),
        Err(CanLayoutError::OutOfRange {
            field: "drive_mps",
            ..
        })
    ));
    let w = WheelCommand {
        steer_rad: f64::INFINITY,
        ..w
    };
    assert_eq!(
        w.encode(n),
        Err(CanLayoutError::NonFinite { field: "steer_rad" })
    );
    let g = JointGains {
        stiffness_nm_per_rad: -1.0,
        ..JointGains::default()
    };
    assert!(matches!(
        g.encode(n),
        Err(CanLayoutError::OutOfRange {
            field: "stiffness_nm_per_rad",
            ..
        })
    ));
    let c = JointCommand {
        torque_nm: f64::NAN,
        enable: true,
    };
    assert_eq!(
        c.encode(n),
        Err(CanLayoutError::NonFinite { field: "torque_nm" })
    );
    let f = WheelFeedback {
        steer_torque_nm: -40.0,
        ..WheelFeedback::default()
    };
    assert!(f.encode(n).is_err());
}

#[test]
fn decode_checks_function_node_and_length() {
    let n = NodeId::new(3).unwrap();
    let cmd = JointCommand {
        torque_nm: 1.0,
        enable: true,
    }
    .encode(n)
    .unwrap();
    assert_eq!(
        JointFeedback::decode(&cmd),
        Err(CanLayoutError::WrongFunction {
            expected: FunctionCode::JointFeedback,
            found: FunctionCode::JointCommand as u8
        })
    );
    let short = CanFrame::new(cmd.id(), &cmd.data()[..2]).unwrap();
    assert_eq!(
        JointCommand::decode(&short),
        Err(CanLayoutError::WrongLength {
            expected: 3,
            found: 2
        })
    );
    let node0 = CanFrame::new(CanId::new(3 << 7).unwrap(), cmd.data()).unwrap();
    assert_eq!(
        JointCommand::decode(&node0),
        Err(CanLayoutError::BadNode(0))
    );
    let node64 = CanFrame::new(CanId::new(3 << 7 | 64).unwrap(), cmd.data()).unwrap();
    assert_eq!(
        JointCommand::decode(&node64),
        Err(CanLayoutError::BadNode(64))
    );
    let unassigned = CanFrame::new(CanId::new(7 << 7 | 1).unwrap(), &[]).unwrap();
    assert_eq!(
        decode_any(&unassigned),
        Err(CanLayoutError::UnknownFunction(7))
    );
}

#[test]
fn decode_refuses_reserved_bits_values_and_codes() {
    let id = id::can_id(FunctionCode::JointCommand, NodeId::new(1).unwrap());
    let flags = CanFrame::new(id, &[0, 0, 0x81]).unwrap();
    assert!(matches!(
        JointCommand::decode(&flags),
        Err(CanLayoutError::ReservedBits {
            field: "flags",
            bits: 0x80
        })
    ));
    let min = CanFrame::new(id, &[0x00, 0x80, 1]).unwrap();
    assert_eq!(
        JointCommand::decode(&min),
        Err(CanLayoutError::ReservedValue { field: "torque_nm" })
    );
    let fb = id::can_id(FunctionCode::WheelFeedback, NodeId::new(9).unwrap());
    let status = CanFrame::new(fb, &[0, 0, 0, 0, 0, 0, 0x10]).unwrap();
    assert!(matches!(
        WheelFeedback::decode(&status),
        Err(CanLayoutError::ReservedBits {
            field: "status",
            ..
        })
    ));
    let hb = id::can_id(FunctionCode::Heartbeat, NodeId::new(9).unwrap());
    let state = CanFrame::new(hb, &[9, 0, 0]).unwrap();
    assert!(matches!(
        Heartbeat::decode(&state),
        Err(CanLayoutError::UnknownCode {
            field: "state",
            value: 9
        })
    ));
    let cmd = CanFrame::new(id::NODE_COMMAND_ID, &[0, 0]).unwrap();
    assert!(matches!(
        NodeCommand::decode(&cmd),
        Err(CanLayoutError::UnknownCode {
            field: "action",
            value: 0
        })
    ));
    let target = CanFrame::new(id::NODE_COMMAND_ID, &[2, 64]).unwrap();
    assert_eq!(
        NodeCommand::decode(&target),
        Err(CanLayoutError::BadNode(64))
    );
}

#[test]
fn byte_layout_is_little_endian_as_documented() {
    let n = NodeId::new(9).unwrap();
    let f = WheelCommand {
        steer_rad: 0.1,
        drive_mps: -0.45,
        enable: true,
    }
    .encode(n)
    .unwrap();
    assert_eq!(f.id().raw(), 0x109);
    // 0.1 rad = 1000 = 0x03E8; -0.45 m/s = -4500 = 0xEE6C.
    assert_eq!(f.data(), &[0xE8, 0x03, 0x6C, 0xEE, 0x01]);
    let stop = NodeCommand {
        action: NodeAction::Stop,
        target: None,
    };
    assert_eq!(stop.encode().id().raw(), 0x000);
    assert_eq!(stop.encode().data(), &[2, 0]);
    assert!(stop.applies_to(n));
    let one = NodeCommand {
        action: NodeAction::Start,
        target: Some(NodeId::new(1).unwrap()),
    };
    assert!(!one.applies_to(n));
}

#[test]
fn irl1_nodes_are_valid_and_do_not_use_host_ids() {
    let desc = crate::robot::RobotDescription::irl1();
    let mut nodes: Vec<u8> = desc
        .arms
        .left
        .joints
        .iter()
        .chain(&desc.arms.right.joints)
        .map(|j| j.can_node)
        .collect();
    nodes.extend(desc.base.wheels.iter().map(|w| w.can_node));
    assert_eq!(nodes, (1..=12).collect::<Vec<u8>>());
    for n in nodes {
        let n = NodeId::new(n).unwrap();
        assert_ne!(n, TORSO_HOST);
        assert_ne!(n, BASE_HOST);
    }
}

/// Cases for the frame fuzzer: `HG_FUZZ_CASES` × 10 (frames are cheap), default 20,000.
fn frame_cases() -> u32 {
    std::env::var("HG_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse::<u32>().ok())
        .unwrap_or(2_000)
        .saturating_mul(10)
}

/// Decodes `frame` with `decode_any` and with every layout's own decoder: no panic, a
/// refusal is a typed error with a description, and what `decode_any` accepts re-encodes
/// to the same bytes (nothing is read that was not there).
fn check_frame(frame: &CanFrame, tally: &mut std::collections::BTreeMap<&'static str, u64>) {
    match decode_any(frame) {
        Ok(any) => {
            let again = match any {
                AnyFrame::NodeCommand(c) => c.encode(),
                AnyFrame::WheelCommand(n, m) => m.encode(n).unwrap(),
                AnyFrame::JointCommand(n, m) => m.encode(n).unwrap(),
                AnyFrame::WheelFeedback(n, m) => m.encode(n).unwrap(),
                AnyFrame::JointFeedback(n, m) => m.encode(n).unwrap(),
                AnyFrame::JointGains(n, m) => m.encode(n).unwrap(),
                AnyFrame::Heartbeat(n, m) => m.encode(n).unwrap(),
            };
            assert_eq!(again, *frame, "{any:?}");
            *tally.entry("accepted").or_default() += 1;
        }
        Err(e) => {
            assert!(!e.to_string().is_empty(), "{e:?}");
            *tally.entry("refused").or_default() += 1;
        }
    }
    let _ = WheelCommand::decode(frame);
    let _ = WheelFeedback::decode(frame);
    let _ = JointCommand::decode(frame);
    let _ = JointFeedback::decode(frame);
    let _ = JointGains::decode(frame);
    let _ = Heartbeat::decode(frame);
    let _ = NodeCommand::decode(frame);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: frame_cases(), failure_persistence: None, ..ProptestConfig::default() })]

    /// Any identifier and any 0..=8 data bytes, and valid frames with a few bits flipped
    /// (structure-aware: mostly the right function and length, wrong values or flags).
    #[test]
    fn fuzzed_frames_never_panic_and_refusals_are_typed(
        id in 0u16..0x800,
        data in proptest::collection::vec(any::<u8>(), 0..=8),
        n in node(),
        fb in (signed(fixed::JOINT_POSITION_RAD), signed(fixed::JOINT_VELOCITY_RADPS), signed(fixed::JOINT_TORQUE_NM)),
        flips in proptest::collection::vec((0usize..8, 0u8..8), 1..4),
    ) {
        let mut tally = std::collections::BTreeMap::new();
        check_frame(&CanFrame::new(CanId::new(id).unwrap(), &data).unwrap(), &mut tally);
        let valid = JointFeedback {
            position_rad: fb.0,
            velocity_radps: fb.1,
            torque_nm: fb.2,
            status: DeviceStatus::default(),
        }
        .encode(n)
        .unwrap();
        let mut bytes = valid.data().to_vec();
        for (i, bit) in flips {
            let i = i % bytes.len();
            bytes[i] ^= 1 << bit;
        }
        check_frame(&CanFrame::new(valid.id(), &bytes).unwrap(), &mut tally);
    }
}

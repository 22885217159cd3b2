//! Proptest strategies for every message, drawing any value the wire bounds allow.

use proptest::collection::vec;
use proptest::prelude::*;

use super::*;
use crate::can::{CanFrame, CanId};
use crate::header::Header;
use crate::name::{BusName, NodeName};
use crate::validate::Range;

fn within(r: Range) -> impl Strategy<Value = f64> {
    r.min..=r.max
}

fn vec3(r: Range) -> impl Strategy<Value = [f64; 3]> {
    [within(r), within(r), within(r)]
}

fn name_string() -> impl Strategy<Value = String> {
    "[a-z0-9_-]{1,32}"
}

fn dotted() -> impl Strategy<Value = String> {
    "[a-z0-9_]{1,20}(\\.[a-z0-9_]{1,20}){0,2}"
}

/// Any header of the current schema.
pub(crate) fn header() -> impl Strategy<Value = Header> {
    (name_string(), any::<u64>(), any::<u64>())
        .prop_map(|(n, seq, stamp)| Header::new(NodeName::new(&n).unwrap(), seq, stamp))
}

fn side() -> impl Strategy<Value = ArmSide> {
    prop_oneof![Just(ArmSide::Left), Just(ArmSide::Right)]
}

/// Any valid [`JointState`].
pub(crate) fn joint_state() -> impl Strategy<Value = JointState> {
    (header(), side(), 1..=bounds::MAX_JOINTS).prop_flat_map(|(header, side, n)| {
        (
            vec(within(bounds::JOINT_POSITION_RAD), n),
            vec(within(bounds::JOINT_VELOCITY_RADPS), n),
            vec(within(bounds::JOINT_TORQUE_NM), n),
        )
            .prop_map(move |(p, v, t)| JointState {
                header: header.clone(),
                side,
                position_rad: p.into_iter().collect(),
                velocity_radps: v.into_iter().collect(),
                torque_nm: t.into_iter().collect(),
            })
    })
}

/// Any valid [`ArmWrench`].
pub(crate) fn arm_wrench() -> impl Strategy<Value = ArmWrench> {
    (
        (header(), side(), vec3(bounds::FORCE_N)),
        within(bounds::WRENCH_TORQUE_NM),
        (vec3(bounds::FORCE_N), vec3(bounds::FORCE_N)),
        vec3(bounds::ROBOT_POINT_M),
        within(bounds::ANGLE_RAD),
        within(bounds::JOINT_TORQUE_NM),
        prop_oneof![Just(EstimatorMode::Paper), Just(EstimatorMode::Exact)],
        any::<bool>(),
    )
        .prop_map(
            |((header, side, f), tz, (fa, fs), hand, tilt, pan, mode, valid)| ArmWrench {
                header,
                side,
                force_base_n: f,
                torque_base_z_nm: tz,
                f_a_base_n: fa,
                f_s_base_n: fs,
                hand_in_base_m: hand,
                shoulder_tilt_rad: tilt,
                pan_torque_nm: pan,
                mode,
                valid,
            },
        )
}

fn cmd_source() -> impl Strategy<Value = CmdSource> {
    proptest::sample::select(CmdSource::ALL.to_vec())
}

/// Any valid [`CmdVel`].
pub(crate) fn cmd_vel() -> impl Strategy<Value = CmdVel> {
    (
        header(),
        cmd_source(),
        within(bounds::LINEAR_SPEED_MPS),
        within(bounds::LINEAR_SPEED_MPS),
        within(bounds::YAW_RATE_RADPS),
    )
        .prop_map(|(header, source, x, y, w)| CmdVel {
            header,
            source,
            x_mps: x,
            y_mps: y,
            yaw_radps: w,
        })
}

fn pose() -> impl Strategy<Value = Pose2> {
    (
        within(bounds::WORLD_POSITION_M),
        within(bounds::WORLD_POSITION_M),
        within(bounds::HEADING_RAD),
    )
        .prop_map(|(x_m, y_m, yaw_rad)| Pose2 { x_m, y_m, yaw_rad })
}

fn twist() -> impl Strategy<Value = Twist2> {
    (
        within(bounds::LINEAR_SPEED_MPS),
        within(bounds::LINEAR_SPEED_MPS),
        within(bounds::YAW_RATE_RADPS),
    )
        .prop_map(|(x_mps, y_mps, yaw_radps)| Twist2 {
            x_mps,
            y_mps,
            yaw_radps,
        })
}

fn wheel() -> impl Strategy<Value = WheelState> {
    (
        within(bounds::ANGLE_RAD),
        within(bounds::LINEAR_SPEED_MPS),
        within(bounds::ANGLE_RAD),
        within(bounds::LINEAR_SPEED_MPS),
    )
        .prop_map(|(s, v, sc, vc)| WheelState {
            steer_rad: s,
            speed_mps: v,
            steer_cmd_rad: sc,
            speed_cmd_mps: vc,
        })
}

/// Any valid [`BaseState`].
pub(crate) fn base_state() -> impl Strategy<Value = BaseState> {
    (
        header(),
        pose(),
        twist(),
        vec(wheel(), 1..=bounds::MAX_WHEELS),
        proptest::sample::select(vec![
            SteeringMode::Driving,
            SteeringMode::Decelerating,
            SteeringMode::Reorienting,
            SteeringMode::Stopped,
            SteeringMode::EStopped,
        ]),
        any::<u32>(),
        proptest::option::of(cmd_source()),
        any::<bool>(),
        proptest::option::of(proptest::sample::select(vec![
            OdometryStatus::Tracking,
            OdometryStatus::Stale,
            OdometryStatus::NoFeedback,
        ])),
        proptest::option::of(wheel_fault()),
    )
        .prop_map(
            |(header, pose, twist, wheels, mode, count, active, latched, odometry, fault)| {
                BaseState {
                    header,
                    pose,
                    twist,
                    wheels: wheels.into_iter().collect(),
                    mode,
                    reorientation_count: count,
                    active_source: active,
                    estop_latched: latched,
                    odometry,
                    wheel_fault: fault,
                }
            },
        )
}

/// Any valid [`WheelFaultState`].
fn wheel_fault() -> impl Strategy<Value = WheelFaultState> {
    prop_oneof![
        (1u8..=127).prop_map(|n| WheelFaultState {
            kind: WheelFaultKind::Silent,
            can_node: Some(n),
        }),
        (1u8..=127).prop_map(|n| WheelFaultState {
            kind: WheelFaultKind::Missing,
            can_node: Some(n),
        }),
        Just(WheelFaultState {
            kind: WheelFaultKind::BusOff,
            can_node: None,
        }),
    ]
}

/// Any valid [`EStop`].
pub(crate) fn estop() -> impl Strategy<Value = EStop> {
    (
        header(),
        prop_oneof![Just(EStopAction::Engage), Just(EStopAction::Reset)],
        "\\PC{0,60}",
    )
        .prop_map(|(header, action, reason)| EStop {
            header,
            action,
            reason,
        })
}

/// Any valid [`Diagnostics`].
pub(crate) fn diagnostics() -> impl Strategy<Value = Diagnostics> {
    (
        header(),
        within(bounds::UPTIME_S),
        proptest::collection::btree_map(dotted(), any::<u64>(), 0..20),
        proptest::collection::btree_map(
            dotted(),
            any::<f64>().prop_filter("finite", |v| v.is_finite()),
            0..20,
        ),
    )
        .prop_map(|(header, uptime_s, counters, gauges)| Diagnostics {
            header,
            uptime_s,
            counters: counters
                .into_iter()
                .map(|(name, value)| Counter { name, value })
                .collect(),
            gauges: gauges
                .into_iter()
                .map(|(name, value)| Gauge { name, value })
                .collect(),
        })
}

fn param_value() -> impl Strategy<Value = ParamValue> {
    prop_oneof![
        any::<f64>()
            .prop_filter("finite", |v| v.is_finite())
            .prop_map(ParamValue::F64),
        any::<bool>().prop_map(ParamValue::Bool),
        "\\PC{0,40}".prop_map(ParamValue::Text),
    ]
}

/// Any valid [`ParamSet`].
pub(crate) fn param_set() -> impl Strategy<Value = ParamSet> {
    (header(), dotted(), param_value()).prop_map(|(header, name, value)| ParamSet {
        header,
        name,
        value,
    })
}

/// Any valid [`ParamReply`].
pub(crate) fn param_reply() -> impl Strategy<Value = ParamReply> {
    (
        header(),
        dotted(),
        proptest::option::of(param_value()),
        proptest::option::of("\\PC{0,40}"),
    )
        .prop_filter("value or error", |(_, _, v, e)| v.is_some() || e.is_some())
        .prop_map(|(header, name, value, error)| ParamReply {
            header,
            name,
            value,
            error,
        })
}

/// Any valid [`SimClock`].
pub(crate) fn sim_clock() -> impl Strategy<Value = SimClock> {
    (header(), any::<u64>()).prop_map(|(header, sim_time_ns)| SimClock {
        header,
        sim_time_ns,
    })
}

/// Any valid [`SimGamepad`].
pub(crate) fn sim_gamepad() -> impl Strategy<Value = SimGamepad> {
    (
        header(),
        proptest::collection::vec(
            (any::<u16>(), any::<u16>(), any::<i32>()).prop_map(|(kind, code, value)| InputEvent {
                kind,
                code,
                value,
            }),
            0..=bounds::MAX_INPUT_EVENTS,
        ),
    )
        .prop_map(|(header, events)| SimGamepad { header, events })
}

fn xy() -> impl Strategy<Value = [f64; 2]> {
    [
        within(bounds::WORLD_POSITION_M),
        within(bounds::WORLD_POSITION_M),
    ]
}

/// Any valid [`SimTruth`].
pub(crate) fn sim_truth() -> impl Strategy<Value = SimTruth> {
    (
        header(),
        pose(),
        twist(),
        proptest::option::of(vec3(bounds::FORCE_N)),
        proptest::option::of(vec3(bounds::FORCE_N)),
        proptest::option::of(xy()),
        within(bounds::DISTANCE_M),
        any::<bool>(),
        vec(
            (xy(), xy()).prop_map(|(start_m, end_m)| WallSegment { start_m, end_m }),
            0..12,
        ),
    )
        .prop_map(
            |(header, pose, twist, left, right, guide, clearance, collision, walls)| SimTruth {
                header,
                pose,
                twist,
                applied_force_base_n: Sided { left, right },
                guide_xy_m: guide,
                min_clearance_m: clearance,
                collision,
                walls,
            },
        )
}

/// Any CAN frame.
pub(crate) fn can_frame() -> impl Strategy<Value = CanFrame> {
    (0..=CanId::MAX, vec(any::<u8>(), 0..=8))
        .prop_map(|(id, data)| CanFrame::new(CanId::new(id).unwrap(), &data).unwrap())
}

/// Any valid [`CanFrames`].
pub(crate) fn can_frames() -> impl Strategy<Value = CanFrames> {
    (
        header(),
        name_string(),
        vec(
            (any::<u64>(), can_frame())
                .prop_map(|(stamp_ns, frame)| StampedCanFrame { stamp_ns, frame }),
            0..40,
        ),
    )
        .prop_map(|(header, bus, frames)| CanFrames {
            header,
            bus: BusName::new(&bus).unwrap(),
            frames,
        })
}

use std::collections::BTreeMap;

use handguide_protocol::can::schedule::{DEFAULT_EXCHANGE_RATE_HZ, Schedule, ScheduleConfig};
use handguide_protocol::can::{
    AnyFrame, BASE_HOST, CanFrame, CanId, DeviceFrame, FaultCode, FunctionCode, Heartbeat,
    JointCommand, JointGains, NodeAction, NodeCommand, NodeId, NodeState, TORSO_HOST, WheelCommand,
    decode_any, timing,
};
use handguide_protocol::robot::{ArmSide, RobotDescription};

use super::*;
use crate::canbus::{BusConfig, BusEvent, CanBus, NodeId as BusNode, StampedFrame};

const MS: u64 = 1_000_000;
/// The test runner's step: 100 µs (10 kHz), fine enough to time everything to 0.1 ms.
const STEP: u64 = 100_000;
const EXCHANGE_NS: u64 = 5 * MS;
const HEARTBEAT_NS: u64 = 100 * MS;

fn node(n: u8) -> NodeId {
    NodeId::new(n).unwrap()
}

fn frame(id: u16, data: &[u8]) -> CanFrame {
    CanFrame::new(CanId::new(id).unwrap(), data).unwrap()
}

fn irl1() -> RobotDescription {
    RobotDescription::irl1()
}

fn heartbeat(host: NodeId, counter: u8) -> CanFrame {
    Heartbeat {
        state: NodeState::Operational,
        fault: FaultCode::None,
        counter,
    }
    .encode(host)
    .unwrap()
}

fn joint_cmd(n: NodeId, torque_nm: f64, enable: bool) -> CanFrame {
    JointCommand { torque_nm, enable }.encode(n).unwrap()
}

fn node_cmd(action: NodeAction, target: Option<NodeId>) -> CanFrame {
    NodeCommand { action, target }.encode()
}

/// A bus with a host node and one device node.
fn rig() -> (CanBus, BusNode, BusNode) {
    let mut bus = CanBus::default();
    let host = bus.attach("host").unwrap();
    let dev = bus.attach("device").unwrap();
    (bus, host, dev)
}

fn times(until_ns: u64) -> impl Iterator<Item = u64> {
    (0..=until_ns).step_by(STEP as usize)
}

/// Joint sensors that move smoothly (and give realistic bit patterns on the wire).
fn joint_sensors(t_ns: u64, phase: f64) -> JointSensors {
    let t = t_ns as f64 * 1e-9;
    let w = std::f64::consts::TAU * 0.8;
    JointSensors {
        position_rad: 0.5 * (w * t + phase).sin(),
        velocity_radps: 0.5 * w * (w * t + phase).cos(),
        torque_nm: 2.0 * (w * t + 2.0 * phase).cos() + 0.3,
    }
}

fn decoded(rx: &[StampedFrame]) -> Vec<(u64, AnyFrame)> {
    rx.iter()
        .map(|f| (f.end_ns, decode_any(&f.frame).unwrap()))
        .collect()
}

#[test]
fn joint_follows_commands_and_reports_feedback_at_its_rate() {
    let desc = irl1();
    let j = &desc.arms.left.joints[0];
    let mut emu = JointModuleEmulator::from_description(j).unwrap();
    let me = emu.node();
    assert_eq!(me.get(), j.can_node);
    let (mut bus, host, dev) = rig();
    let torque_at = |t: u64| 5.0 * (t as f64 * 1e-9 * 4.4).sin() + 0.0123;
    let mut last_cmd: Option<(u64, f64)> = None;
    let mut rx = Vec::new();
    let mut checked = 0;
    for t in times(1000 * MS) {
        emu.update_sensors(joint_sensors(t, 0.3));
        if t % EXCHANGE_NS == 0 {
            bus.transmit(host, joint_cmd(me, torque_at(t), true), t)
                .unwrap();
            last_cmd = Some((t, torque_at(t)));
        }
        if t % HEARTBEAT_NS == 0 {
            let counter = (t / HEARTBEAT_NS) as u8;
            bus.transmit(host, heartbeat(TORSO_HOST, counter), t)
                .unwrap();
        }
        step_device(&mut bus, dev, &mut emu, t);
        rx.extend(bus.drain(host));
        // Half a millisecond after each command (it is on the wire for < 0.1 ms), the power
        // stage applies exactly the decoded torque.
        if let Some((sent, torque)) = last_cmd
            && t == sent + 5 * STEP
        {
            let act = emu.actuator_command();
            assert_eq!(act.mode, JointMode::Torque, "t = {t}");
            assert!(
                (act.torque_nm - torque).abs() <= 0.5e-3 + 1e-12,
                "{act:?} vs {torque}"
            );
            checked += 1;
        }
    }
    assert_eq!(checked, 200);
    let c = *emu.counters();
    // The command sent at 1000 ms is still on the wire.
    assert_eq!(c.commands_applied, 200);
    assert_eq!((c.rx_invalid, c.rx_out_of_range, c.rx_ignored), (0, 0, 0));
    assert_eq!(emu.state(), NodeState::Operational);

    let frames = decoded(&rx);
    let feedback: Vec<_> = frames
        .iter()
        .filter_map(|(end, f)| match f {
            AnyFrame::JointFeedback(n, fb) if *n == me => Some((*end, *fb)),
            _ => None,
        })
        .collect();
    // Due at 0, 5, ..., 995 ms (the one due at 1000 ms has not ended yet): 200 Hz.
    assert_eq!(feedback.len(), 200);
    for (k, (end, fb)) in feedback.iter().enumerate() {
        let due = k as u64 * EXCHANGE_NS;
        // Each one ends shortly after it was due (behind the command that shares the slot).
        assert!(*end > due && *end < due + MS, "feedback {k} ended at {end}");
        let s = joint_sensors(due, 0.3);
        assert!((fb.position_rad - s.position_rad).abs() <= 0.5e-4 + 1e-12);
        assert!((fb.velocity_radps - s.velocity_radps).abs() <= 0.5e-3 + 1e-12);
        assert!((fb.torque_nm - s.torque_nm).abs() <= 0.5e-3 + 1e-12);
        // The first one goes out before the first command has arrived.
        assert_eq!(fb.status.enabled, k > 0, "feedback {k}");
        assert!(!fb.status.fault && !fb.status.command_timeout);
    }
    let periods: Vec<u64> = feedback.windows(2).map(|w| w[1].0 - w[0].0).collect();
    assert!(
        periods.iter().all(|p| p.abs_diff(EXCHANGE_NS) < 200_000),
        "{periods:?}"
    );

    let heartbeats: Vec<Heartbeat> = frames
        .iter()
        .filter_map(|(_, f)| match f {
            AnyFrame::Heartbeat(n, hb) if *n == me => Some(*hb),
            _ => None,
        })
        .collect();
    assert_eq!(heartbeats.len(), 10, "10 Hz");
    assert_eq!(heartbeats[0].state, NodeState::Boot, "boot-up heartbeat");
    for (k, hb) in heartbeats.iter().enumerate() {
        assert_eq!(hb.counter, k as u8);
        if k > 0 {
            assert_eq!(hb.state, NodeState::Operational);
        }
    }
}

#[test]
fn joint_local_impedance_loop_and_brake() {
    let desc = irl1();
    let j = &desc.arms.left.joints[1]; // shoulder tilt, 20 N·m
    let mut emu = JointModuleEmulator::from_description(j).unwrap();
    let me = emu.node();
    let s = JointSensors {
        position_rad: 0.2,
        velocity_radps: -0.5,
        torque_nm: 1.0,
    };
    emu.update_sensors(s);
    // Boot: the brake, b = 20 N·m / 2 rad/s.
    let act = emu.actuator_command();
    assert_eq!(
        act.mode,
        JointMode::Brake {
            damping_nms_per_rad: 10.0
        }
    );
    assert!((act.torque_nm - 5.0).abs() < 1e-12);
    let gains = JointGains {
        stiffness_nm_per_rad: 12.5,
        damping_nms_per_rad: 0.75,
        reference_rad: 0.6,
    };
    emu.receive(&gains.encode(me).unwrap(), 0);
    emu.receive(&joint_cmd(me, 1.5, true), 10);
    assert_eq!(emu.state(), NodeState::Operational);
    let act = emu.actuator_command();
    let expected = 1.5 + 12.5 * (0.6 - 0.2) + 0.75 * 0.5;
    assert!(matches!(act.mode, JointMode::Impedance { .. }));
    assert!((act.torque_nm - expected).abs() < 1e-9, "{act:?}");
    assert!(!act.limited);
    // A spring far out saturates at the joint's limit and says so.
    emu.update_sensors(JointSensors {
        position_rad: -1.3,
        ..s
    });
    let act = emu.actuator_command();
    assert_eq!(act.torque_nm, 20.0);
    assert!(act.limited);
    // Disabled: back to the brake.
    emu.receive(&joint_cmd(me, 1.5, false), 20);
    assert!(matches!(
        emu.actuator_command().mode,
        JointMode::Brake { .. }
    ));
    // A measurement that does not fit its field never reaches CAN: counted, not sent.
    emu.update_sensors(JointSensors {
        position_rad: 4.0,
        ..s
    });
    let mut out = Vec::new();
    emu.poll(0, &mut out);
    assert!(out.iter().all(|(_, f)| f.id().raw() != 0x282));
    assert_eq!(emu.counters().tx_encode_errors, 1);
    emu.update_sensors(s);
    // The zero-torque choice.
    let cfg = JointModuleConfig::for_joint(j, JointSafeState::ZeroTorque);
    let mut off = JointModuleEmulator::new(me, cfg);
    off.update_sensors(s);
    assert_eq!(off.actuator_command().mode, JointMode::Off);
    assert_eq!(off.actuator_command().torque_nm, 0.0);
    // A NaN from the physics is a sensor fault: zero torque, not NaN torque.
    emu.update_sensors(JointSensors {
        velocity_radps: f64::NAN,
        ..s
    });
    assert_eq!(emu.fault(), FaultCode::EncoderError);
    let act = emu.actuator_command();
    assert_eq!((act.mode, act.torque_nm), (JointMode::Off, 0.0));
}

#[test]
fn joint_host_timeout_brakes_reports_and_needs_explicit_reenable() {
    let desc = irl1();
    let j = &desc.arms.right.joints[1]; // right shoulder tilt, node 6
    let mut emu = JointModuleEmulator::from_description(j).unwrap();
    let me = emu.node();
    let b = emu.config().brake_damping_nms_per_rad;
    let (mut bus, host, dev) = rig();
    let velocity = 0.4;
    let mut rx = Vec::new();
    let mut last_arrival = 0;
    let mut fault_at = None;
    for t in times(700 * MS) {
        emu.update_sensors(JointSensors {
            position_rad: 0.1 + velocity * t as f64 * 1e-9,
            velocity_radps: velocity,
            torque_nm: 0.5,
        });
        // Commands until 300 ms, then nothing until 400 ms, then again (a host that came
        // back); heartbeats throughout.
        let commanding = t <= 300 * MS || t >= 400 * MS;
        if commanding && t % EXCHANGE_NS == 0 {
            bus.transmit(host, joint_cmd(me, 3.0, true), t).unwrap();
        }
        if t % HEARTBEAT_NS == 0 {
            bus.transmit(host, heartbeat(TORSO_HOST, (t / HEARTBEAT_NS) as u8), t)
                .unwrap();
        }
        if t == 500 * MS {
            bus.transmit(host, node_cmd(NodeAction::ResetFault, Some(me)), t)
                .unwrap();
        }
        if t == 520 * MS {
            bus.transmit(host, node_cmd(NodeAction::Start, None), t)
                .unwrap();
        }
        let applied = emu.counters().commands_applied;
        step_device(&mut bus, dev, &mut emu, t);
        rx.extend(bus.drain(host));
        if emu.counters().commands_applied > applied && t <= 301 * MS {
            // Arrival of a command: its end on the wire lies in (t − STEP, t].
            last_arrival = t;
        }
        if fault_at.is_none() && emu.state() == NodeState::Fault {
            fault_at = Some(t);
            assert_eq!(emu.fault(), FaultCode::CommandTimeout);
        }
        let act = emu.actuator_command();
        match t {
            _ if t > STEP && t < 350 * MS => {
                assert_eq!(emu.state(), NodeState::Operational, "t = {t}");
                assert_eq!(act.mode, JointMode::Torque);
            }
            _ if (351 * MS..520 * MS).contains(&t) => {
                // Braked from the timeout on; resumed commands change nothing; the reset
                // (it arrives within 1 ms, behind that instant's command and heartbeat)
                // leaves it stopped and braked.
                let state = match t {
                    _ if t < 500 * MS => Some(NodeState::Fault),
                    _ if t >= 501 * MS => Some(NodeState::Stopped),
                    _ => None,
                };
                if let Some(state) = state {
                    assert_eq!(emu.state(), state, "t = {t}");
                }
                assert_eq!(
                    act.mode,
                    JointMode::Brake {
                        damping_nms_per_rad: b
                    }
                );
                assert!((act.torque_nm + b * velocity).abs() < 1e-12);
            }
            _ if t >= 526 * MS => {
                // Started, and the first command after the start (525 ms) drives again.
                assert_eq!(emu.state(), NodeState::Operational, "t = {t}");
                assert_eq!(act.mode, JointMode::Torque);
                assert!((act.torque_nm - 3.0).abs() < 1e-12);
            }
            _ => {}
        }
    }
    let fault_at = fault_at.unwrap();
    // The watchdog trips 50 ms after the last valid command, to the step.
    let deadline = last_arrival - STEP;
    assert!(
        fault_at >= deadline + 50 * MS && fault_at <= last_arrival + 50 * MS + STEP,
        "last command at {last_arrival}, fault at {fault_at}"
    );
    let c = *emu.counters();
    assert!(
        c.rx_ignored >= 20,
        "commands from 400 to 520 ms ignored: {c:?}"
    );
    assert_eq!(c.faults, 1);

    // What the host saw: the timeout in the heartbeats and in the feedback status.
    let frames = decoded(&rx);
    let hb_fault: Vec<(u64, Heartbeat)> = frames
        .iter()
        .filter_map(|(end, f)| match f {
            AnyFrame::Heartbeat(n, hb) if *n == me && hb.state == NodeState::Fault => {
                Some((*end, *hb))
            }
            _ => None,
        })
        .collect();
    // Heartbeats at 400 and 500 ms report it.
    assert_eq!(hb_fault.len(), 2, "{hb_fault:?}");
    assert!(
        hb_fault
            .iter()
            .all(|(_, hb)| hb.fault == FaultCode::CommandTimeout)
    );
    let fb_timeout = frames
        .iter()
        .filter(|(end, f)| {
            matches!(f, AnyFrame::JointFeedback(n, fb)
                if *n == me && fb.status.command_timeout && fb.status.fault && !fb.status.enabled)
                && *end > fault_at
                && *end < 500 * MS
        })
        .count();
    assert!(fb_timeout >= 29, "{fb_timeout}");
    let hb_after: Vec<_> = frames
        .iter()
        .filter_map(|(end, f)| match f {
            AnyFrame::Heartbeat(n, hb) if *n == me && *end > 600 * MS => Some(*hb),
            _ => None,
        })
        .collect();
    assert_eq!(hb_after.len(), 1);
    assert_eq!(
        (hb_after[0].state, hb_after[0].fault),
        (NodeState::Operational, FaultCode::None)
    );
}

/// A wheel's steering and drive, each following its setpoint within its rate limit.
fn wheel_plant(s: &mut WheelSensors, set: WheelActuation, dt: f64) {
    let toward = |x: f64, target: f64, max_step: f64| x + (target - x).clamp(-max_step, max_step);
    s.steer_rad = toward(s.steer_rad, set.steer_rad, 1.5 * dt);
    s.drive_mps = toward(s.drive_mps, set.drive_mps, 0.8 * dt);
    s.steer_torque_nm = 0.2 * (set.steer_rad - s.steer_rad);
}

#[test]
fn wheel_module_stops_driving_when_its_host_falls_silent_and_keeps_its_steer() {
    let desc = irl1();
    let w = &desc.base.wheels[1]; // rear_left, node 10
    let mut emu = WheelModuleEmulator::from_description(w).unwrap();
    let me = emu.node();
    let (mut bus, host, dev) = rig();
    let cmd = WheelCommand {
        steer_rad: 0.6,
        drive_mps: 0.4,
        enable: true,
    };
    let mut sensors = WheelSensors::default();
    let mut last_arrival = 0;
    let mut stopped_at = None;
    let mut held = None;
    let mut rx = Vec::new();
    for t in times(1500 * MS) {
        wheel_plant(&mut sensors, emu.setpoint(), STEP as f64 * 1e-9);
        emu.update_sensors(sensors);
        if t == 800 * MS {
            // The base computer dies: neither commands nor heartbeats from now on.
            bus.set_silent(host, true).unwrap();
        }
        if t == 1200 * MS {
            // It comes back and streams commands again.
            bus.set_silent(host, false).unwrap();
        }
        if t % EXCHANGE_NS == 0 {
            bus.transmit(host, cmd.encode(me).unwrap(), t).unwrap();
        }
        if t % HEARTBEAT_NS == 0 {
            bus.transmit(host, heartbeat(BASE_HOST, 0), t).unwrap();
        }
        let applied = emu.counters().commands_applied;
        step_device(&mut bus, dev, &mut emu, t);
        rx.extend(bus.drain(host));
        if emu.counters().commands_applied > applied && t < 800 * MS {
            last_arrival = t;
        }
        let set = emu.setpoint();
        if t > STEP && t < 800 * MS {
            assert_eq!(
                set,
                WheelActuation {
                    steer_rad: 0.6,
                    drive_mps: 0.4,
                    enabled: true
                }
            );
        }
        if set.drive_mps == 0.0 && t > 800 * MS {
            let h = *held.get_or_insert(set.steer_rad);
            stopped_at.get_or_insert(t);
            // Steering held where it was, whatever happens next.
            assert_eq!(set.steer_rad, h, "t = {t}");
            assert!(!set.enabled);
        }
    }
    let stopped_at = stopped_at.unwrap();
    assert!(
        stopped_at <= last_arrival + 50 * MS + STEP && stopped_at + STEP >= last_arrival + 50 * MS,
        "last command {last_arrival}, zero drive at {stopped_at}"
    );
    assert!(
        stopped_at - last_arrival < 200 * MS,
        "docs/DESIGN.md §9: within 200 ms"
    );
    let held = held.unwrap();
    assert!((held - 0.6).abs() < 1e-9, "the heading is kept: {held}");
    // The first cause is kept: the host's heartbeat silence later does not replace it, and
    // the commands that resumed at 1.2 s changed nothing.
    assert_eq!(
        (emu.state(), emu.fault()),
        (NodeState::Fault, FaultCode::CommandTimeout)
    );
    assert_eq!(emu.setpoint().drive_mps, 0.0);
    assert!(emu.counters().rx_ignored >= 59);
    assert!(sensors.drive_mps.abs() < 1e-9, "the wheel has stopped");
    let hb = decoded(&rx)
        .into_iter()
        .filter_map(|(_, f)| match f {
            AnyFrame::Heartbeat(n, hb) if n == me => Some(hb),
            _ => None,
        })
        .next_back()
        .unwrap();
    assert_eq!(
        (hb.state, hb.fault),
        (NodeState::Fault, FaultCode::CommandTimeout)
    );

    // Re-enabled explicitly: reset, start, and a fresh command.
    emu.receive(&node_cmd(NodeAction::ResetFault, None), 1500 * MS);
    assert_eq!(emu.setpoint().drive_mps, 0.0);
    emu.receive(&node_cmd(NodeAction::Start, Some(me)), 1500 * MS);
    assert_eq!(emu.setpoint().drive_mps, 0.0, "start alone does not drive");
    emu.receive(&cmd.encode(me).unwrap(), 1500 * MS);
    assert_eq!(emu.setpoint().drive_mps, 0.4);
}

#[test]
fn garbage_frames_are_counted_and_never_acted_on() {
    let desc = irl1();
    let j = &desc.arms.left.joints[0]; // node 1, 20 N·m, −1.2..1.2 rad
    let mut emu = JointModuleEmulator::from_description(j).unwrap();
    let me = emu.node();
    assert_eq!(me.get(), 1);
    let (mut bus, host, dev) = rig();
    let invalid = [
        frame(0x181, &[0x10, 0x00]),                      // JointCommand, 2 bytes
        frame(0x181, &[0x10, 0x00, 0x01, 0, 0, 0, 0, 0]), // JointCommand, 8 bytes
        frame(0x181, &[0x00, 0x80, 0x01]),                // raw −32768: reserved
        frame(0x181, &[0x10, 0x27, 0x03]),                // reserved flag bit
        frame(0x301, &[0, 0, 0, 0, 0]),                   // JointGains, 5 bytes
        frame(0x401, &[1, 2, 3]),                         // unassigned function code 8
        frame(0x281, &[0; 7]),                            // our own feedback id, from elsewhere
        frame(0x101, &[0; 5]),                            // a wheel command for our id
        frame(0x000, &[0x07, 0x00]),                      // unknown node action
        frame(0x000, &[0x02]),                            // node command, 1 byte
        frame(0x000, &[0x02, 0x40]),                      // node command, target 64
        frame(0x73E, &[0x09, 0x00, 0x00]),                // host heartbeat, unknown state
    ];
    let out_of_range = [
        frame(0x181, &[0xA8, 0x61, 0x01]), // 25 N·m > 20 N·m
        JointGains {
            stiffness_nm_per_rad: 10.0,
            damping_nms_per_rad: 0.5,
            reference_rad: 3.0, // beyond 1.2 rad
        }
        .encode(me)
        .unwrap(),
    ];
    let not_ours = [
        frame(0x182, &[0x00, 0x80, 0x01]), // garbage for node 2
        joint_cmd(node(2), 30.0, true),
        frame(0x702, &[0xFF, 0xFF, 0xFF]), // node 2's heartbeat, garbage
    ];
    let mut last_valid = 0;
    let mut fault_at = None;
    for t in times(150 * MS) {
        emu.update_sensors(joint_sensors(t, 0.0));
        if t % EXCHANGE_NS == 0 {
            if t <= 20 * MS {
                bus.transmit(host, joint_cmd(me, 2.0, true), t).unwrap();
            } else {
                // After 20 ms only out-of-range commands: they must not keep it alive.
                bus.transmit(host, out_of_range[0], t).unwrap();
            }
        }
        if t == 12 * MS {
            for f in invalid.iter().chain(&out_of_range).chain(&not_ours) {
                bus.transmit(host, *f, t).unwrap();
            }
        }
        let applied = emu.counters().commands_applied;
        step_device(&mut bus, dev, &mut emu, t);
        bus.drain(host);
        if emu.counters().commands_applied > applied {
            last_valid = t;
        }
        if t > STEP && t < 70 * MS {
            let act = emu.actuator_command();
            assert_eq!(
                (act.mode, act.torque_nm),
                (JointMode::Torque, 2.0),
                "t = {t}"
            );
            assert_eq!(emu.gains(), JointGains::default());
        }
        if fault_at.is_none() && emu.state() == NodeState::Fault {
            fault_at = Some(t);
        }
    }
    let c = *emu.counters();
    assert_eq!(c.rx_invalid, invalid.len() as u64, "{c:?}");
    // The two at 12 ms, then one every 5 ms from 25 ms to 145 ms (150 ms is on the wire).
    assert_eq!(c.rx_out_of_range, 2 + 25, "{c:?}");
    assert_eq!(c.commands_applied, 5, "0, 5, 10, 15, 20 ms");
    assert_eq!(c.gains_applied, 0);
    assert_eq!(emu.fault(), FaultCode::CommandTimeout);
    let fault_at = fault_at.unwrap();
    assert!(fault_at <= last_valid + 50 * MS && fault_at + STEP >= last_valid + 50 * MS - STEP);

    // A wheel refuses setpoints beyond its own limits (0.8 m/s, ±1.8326 rad).
    let w = &desc.base.wheels[0];
    let mut wheel = WheelModuleEmulator::from_description(w).unwrap();
    let wn = wheel.node();
    let good = WheelCommand {
        steer_rad: 0.3,
        drive_mps: 0.2,
        enable: true,
    };
    wheel.receive(&good.encode(wn).unwrap(), 0);
    for bad in [
        WheelCommand {
            drive_mps: 1.0,
            ..good
        },
        WheelCommand {
            steer_rad: -2.0,
            ..good
        },
    ] {
        wheel.receive(&bad.encode(wn).unwrap(), 1);
    }
    wheel.receive(&frame(0x109, &[0, 0, 0, 0, 0x05]), 2);
    wheel.receive(&frame(0x189, &[0, 0, 1]), 2); // a joint command for a wheel
    let c = *wheel.counters();
    assert_eq!(
        (c.commands_applied, c.rx_out_of_range, c.rx_invalid),
        (1, 2, 2)
    );
    assert_eq!(wheel.setpoint().drive_mps, 0.2);
}

#[test]
fn device_set_builds_the_twelve_modules() {
    let desc = irl1();
    let mut bus = CanBus::default();
    let set = DeviceSet::new(&desc, &mut bus, DeviceSetConfig::default()).unwrap();
    let nodes: Vec<u8> = set.nodes().iter().map(|n| n.get()).collect();
    assert_eq!(nodes, (1..=12).collect::<Vec<u8>>());
    let names: Vec<&str> = set.devices().map(|(n, _, _)| n).collect();
    assert_eq!(names[0], "joint_left_shoulder_pan");
    assert_eq!(names[7], "joint_right_elbow");
    assert_eq!(names[8], "wheel_front_left");
    assert_eq!(set.joint(ArmSide::Right, 3).unwrap().node(), node(8));
    assert_eq!(set.wheel(3).unwrap().node(), node(12));
    assert_eq!(bus.node_ids().count(), 12);
    for (_, b, d) in set.devices() {
        assert_eq!(set.bus_node(d.node()), Some(b));
        assert_eq!(d.state(), NodeState::Boot);
    }
    assert!(matches!(
        DeviceSet::new(&desc, &mut bus, DeviceSetConfig::default()),
        Err(DeviceError::Bus(_))
    ));
}

#[test]
fn host_monitor_flags_silent_and_bus_off_devices_and_devices_flag_a_silent_host() {
    let desc = irl1();
    let mut bus = CanBus::default();
    let torso = bus.attach("torso").unwrap();
    let base = bus.attach("base").unwrap();
    let mut set = DeviceSet::new(&desc, &mut bus, DeviceSetConfig::default()).unwrap();
    let mut monitor = HostMonitor::new(set.nodes(), 0);
    let mut events = Vec::new();
    let mut last_hb: BTreeMap<u8, u64> = BTreeMap::new();
    let mut lost_gap = BTreeMap::new();
    let (silent, bus_off) = (node(3), node(10));
    for t in times(2000 * MS) {
        if t == 1000 * MS {
            set.set_silent(&mut bus, silent, true).unwrap();
            set.force_bus_off(&mut bus, bus_off).unwrap();
        }
        if t == 1600 * MS {
            set.set_silent(&mut bus, silent, false).unwrap();
        }
        if t % HEARTBEAT_NS == 0 {
            let c = (t / HEARTBEAT_NS) as u8;
            // The torso host falls silent at 1.5 s; the base host keeps going.
            if t < 1500 * MS {
                bus.transmit(torso, heartbeat(TORSO_HOST, c), t).unwrap();
            }
            bus.transmit(base, heartbeat(BASE_HOST, c), t).unwrap();
        }
        set.step(&mut bus, t);
        bus.drain(base);
        for f in bus.drain(torso) {
            if monitor.observe(&f.frame, f.end_ns) {
                let (_, n) = handguide_protocol::can::id::split_id(f.frame.id());
                last_hb.insert(n, f.end_ns);
            }
        }
        for e in monitor.poll(t) {
            if let MonitorEvent::Lost {
                node,
                last_heartbeat_ns: Some(last),
                at_ns,
            } = e
            {
                lost_gap.insert(node.get(), at_ns - last);
                assert_eq!(last_hb[&node.get()], last);
            }
            events.push(e);
        }
    }
    // Exactly the two devices were lost, each just over 300 ms after its last heartbeat.
    let lost: Vec<u8> = lost_gap.keys().copied().collect();
    assert_eq!(lost, vec![3, 10], "{events:?}");
    for gap in lost_gap.values() {
        assert!(*gap > 300 * MS && *gap <= 300 * MS + STEP, "{gap}");
    }
    assert_eq!(monitor.lost_total(), 2);
    // The silent one came back when its transmitter did; the bus-off one did not.
    let recovered: Vec<u64> = events
        .iter()
        .filter_map(|e| match e {
            MonitorEvent::Recovered { node, at_ns } if *node == silent => Some(*at_ns),
            _ => None,
        })
        .collect();
    assert_eq!(recovered.len(), 1, "{events:?}");
    assert!(recovered[0] > 1600 * MS && recovered[0] < 1700 * MS + MS);
    assert_eq!(monitor.silent_nodes(2000 * MS), vec![bus_off]);
    assert!(monitor.health(bus_off).unwrap().silent);
    // The bus-off module knows it: it faulted with a bus error at once.
    assert_eq!(
        set.device(bus_off).map(|d| (d.state(), d.fault())),
        Some((NodeState::Fault, FaultCode::BusError))
    );
    assert!(set.device(bus_off).unwrap().counters().tx_refused > 0);
    // The other side: every joint module lost the torso host (last heartbeat at 1.4 s) and
    // says so in its heartbeat; the wheels, watching the base host, did not.
    for j in set.arm(ArmSide::Left).chain(set.arm(ArmSide::Right)) {
        assert_eq!(
            (j.state(), j.fault()),
            (NodeState::Fault, FaultCode::HostSilent),
            "joint {}",
            j.node().get()
        );
        if j.node() != silent {
            let seen = monitor.health(j.node()).unwrap().last.unwrap();
            assert_eq!(
                (seen.state, seen.fault),
                (NodeState::Fault, FaultCode::HostSilent)
            );
        }
    }
    for w in set.wheels().filter(|w| w.node() != bus_off) {
        assert_eq!(w.state(), NodeState::Operational);
    }
    assert_eq!(monitor.invalid_heartbeats(), 0);
}

#[test]
fn host_monitor_reports_a_hung_counter_and_never_heard_devices() {
    let n = node(5);
    let mut m = HostMonitor::new([n, node(6)], 1000);
    let hb = |counter| Heartbeat {
        state: NodeState::Operational,
        fault: FaultCode::None,
        counter,
    };
    for (k, c) in [0u8, 1, 1, 1, 1].into_iter().enumerate() {
        m.on_heartbeat(n, hb(c), 1000 + k as u64 * HEARTBEAT_NS);
    }
    let events = m.poll(1000 + 4 * HEARTBEAT_NS);
    assert!(events.contains(&MonitorEvent::Hung {
        node: n,
        at_ns: 1000 + 4 * HEARTBEAT_NS
    }));
    // Node 6 never spoke: lost 300 ms after the monitor started.
    assert!(events.contains(&MonitorEvent::Lost {
        node: node(6),
        last_heartbeat_ns: None,
        at_ns: 1000 + 4 * HEARTBEAT_NS
    }));
    assert!(m.health(n).unwrap().hung);
    m.on_heartbeat(n, hb(2), 1000 + 5 * HEARTBEAT_NS);
    assert!(!m.health(n).unwrap().hung);
    // Frames other than heartbeats of watched nodes are not its business.
    assert!(!m.observe(&joint_cmd(n, 1.0, true), 0));
    assert!(!m.observe(&heartbeat(node(7), 0), 0));
    assert!(!m.observe(&frame(0x705, &[9, 9, 9]), 0));
    assert_eq!(m.invalid_heartbeats(), 1);
}

#[test]
fn a_restarted_module_comes_back_stopped_until_fresh_commands() {
    let desc = irl1();
    let mut emu = WheelModuleEmulator::from_description(&desc.base.wheels[2]).unwrap();
    let me = emu.node();
    let cmd = WheelCommand {
        steer_rad: -0.4,
        drive_mps: 0.3,
        enable: true,
    };
    emu.receive(&cmd.encode(me).unwrap(), 0);
    assert!(emu.setpoint().enabled);
    emu.update_sensors(WheelSensors {
        steer_rad: -0.35,
        ..WheelSensors::default()
    });
    emu.restart(MS);
    assert_eq!(emu.state(), NodeState::Boot);
    assert_eq!(
        emu.setpoint(),
        WheelActuation {
            steer_rad: -0.35,
            drive_mps: 0.0,
            enabled: false
        }
    );
    let mut out = Vec::new();
    emu.poll(MS, &mut out);
    let (at, hb) = out.iter().find(|(_, f)| f.id().raw() == 0x70B).unwrap();
    assert_eq!(*at, MS);
    let (_, hb) = Heartbeat::decode(hb).unwrap();
    assert_eq!((hb.state, hb.counter), (NodeState::Boot, 0));
    emu.receive(&cmd.encode(me).unwrap(), 2 * MS);
    assert_eq!(emu.setpoint().drive_mps, 0.3);
}

#[test]
fn twelve_devices_at_200_hz_load_the_bus_as_the_schedule_says() {
    let desc = irl1();
    let config = BusConfig {
        record_events: true,
        ..BusConfig::default()
    };
    let mut bus = CanBus::new(config).unwrap();
    let torso = bus.attach("torso").unwrap();
    let base = bus.attach("base").unwrap();
    let mut set = DeviceSet::new(&desc, &mut bus, DeviceSetConfig::default()).unwrap();
    let joints: Vec<(NodeId, f64)> = set
        .arm(ArmSide::Left)
        .chain(set.arm(ArmSide::Right))
        .map(|j| (j.node(), j.config().max_torque_nm))
        .collect();
    let wheels: Vec<NodeId> = set.wheels().map(|w| w.node()).collect();
    let gains: Vec<JointGains> = ArmSide::BOTH
        .iter()
        .flat_map(|s| desc.arms.get(*s).joints.iter())
        .map(|j| JointGains {
            stiffness_nm_per_rad: j.impedance.stiffness_nm_per_rad,
            damping_nms_per_rad: j.impedance.damping_nms_per_rad,
            reference_rad: j.impedance.neutral_rad,
        })
        .collect();
    let (from, to) = (100 * MS, 2100 * MS);
    let mut wheel_sensors = vec![WheelSensors::default(); wheels.len()];
    for t in times(to + 5 * MS) {
        let ts = t as f64 * 1e-9;
        for side in ArmSide::BOTH {
            let phase = if side == ArmSide::Left { 0.0 } else { 1.0 };
            let s: Vec<JointSensors> = (0..4)
                .map(|k| joint_sensors(t, phase + 0.7 * k as f64))
                .collect();
            set.update_arm_sensors(side, &s).unwrap();
        }
        let setpoints = set.wheel_setpoints();
        for (s, p) in wheel_sensors.iter_mut().zip(&setpoints) {
            wheel_plant(s, *p, STEP as f64 * 1e-9);
        }
        set.update_wheel_sensors(&wheel_sensors).unwrap();
        if t % EXCHANGE_NS == 0 {
            for (k, &(n, max)) in joints.iter().enumerate() {
                let tau = 0.4 * max * (ts * 3.1 + k as f64).sin();
                bus.transmit(torso, joint_cmd(n, tau, true), t).unwrap();
            }
            for (k, &n) in wheels.iter().enumerate() {
                let cmd = WheelCommand {
                    steer_rad: 0.8 * (ts * 0.9 + k as f64).sin(),
                    drive_mps: 0.3 * (ts * 1.3 + k as f64).cos(),
                    enable: true,
                };
                bus.transmit(base, cmd.encode(n).unwrap(), t).unwrap();
            }
        }
        if t % HEARTBEAT_NS == 0 {
            let c = (t / HEARTBEAT_NS) as u8;
            bus.transmit(torso, heartbeat(TORSO_HOST, c), t).unwrap();
            bus.transmit(base, heartbeat(BASE_HOST, c), t).unwrap();
            for (&(n, _), g) in joints.iter().zip(&gains) {
                bus.transmit(torso, g.encode(n).unwrap(), t).unwrap();
            }
        }
        set.step(&mut bus, t);
        bus.drain(torso);
        bus.drain(base);
    }
    // Every module followed and nothing was refused.
    for (name, _, d) in set.devices() {
        let c = d.counters();
        assert_eq!(d.state(), NodeState::Operational, "{name}");
        assert_eq!(
            c.rx_invalid + c.rx_out_of_range + c.tx_refused,
            0,
            "{name}: {c:?}"
        );
    }

    // What went on the wire in [0.1 s, 2.1 s): frames per function, actual bits.
    let mut frames: BTreeMap<u8, u64> = BTreeMap::new();
    let mut bits = 0u64;
    let mut unstuffed = 0u64;
    for e in bus.take_events() {
        if let BusEvent::Delivered {
            id,
            start_ns,
            bits: b,
            ..
        } = e
            && (from..to).contains(&start_ns)
        {
            let (function, _) = handguide_protocol::can::id::split_id(id);
            *frames.entry(function).or_default() += 1;
            bits += u64::from(b);
            let len = match FunctionCode::from_code(function).unwrap() {
                FunctionCode::WheelCommand => 5,
                FunctionCode::JointCommand => 3,
                FunctionCode::WheelFeedback | FunctionCode::JointFeedback => 7,
                FunctionCode::JointGains => 6,
                FunctionCode::Heartbeat => 3,
                FunctionCode::NodeCommand => 2,
            };
            unstuffed += u64::from(timing::unstuffed_frame_bits(len));
        }
    }
    let seconds = (to - from) as f64 * 1e-9;
    // The schedule of this traffic: IRL-1's streams, heartbeats from the 12 emulated modules
    // and the 2 hosts (the protocol's 54.8 % counts all 20 modules of the real robot).
    let schedule = Schedule::new(&ScheduleConfig {
        heartbeat_senders: 12 + 2,
        ..ScheduleConfig::for_robot(&desc, DEFAULT_EXCHANGE_RATE_HZ)
    });
    for s in &schedule.streams {
        let measured = frames.get(&(s.function as u8)).copied().unwrap_or(0) as f64 / seconds;
        assert_eq!(measured, s.frames_per_s, "{:?}", s.function);
    }
    let total_frames: u64 = frames.values().sum();
    assert_eq!(total_frames as f64 / seconds, schedule.frames_per_s());
    let measured_load = bits as f64 / seconds / 1e6;
    let floor_load = unstuffed as f64 / seconds / 1e6;
    let worst_load = schedule.load_fraction();
    let stuff_per_frame = (bits - unstuffed) as f64 / total_frames as f64;
    let worst_stuff_per_frame =
        (schedule.bits_per_s() - unstuffed as f64 / seconds) / schedule.frames_per_s();
    println!(
        "12 devices + 2 hosts at 200 Hz: {} frames/s; measured load {:.2} % \
         (actual stuffing, {stuff_per_frame:.2} stuff bits/frame), schedule worst case \
         {:.2} % ({worst_stuff_per_frame:.2} stuff bits/frame), unstuffed floor {:.2} %; \
         bus stats load_run {:.2} %, max queue latency {} µs",
        schedule.frames_per_s(),
        measured_load * 100.0,
        worst_load * 100.0,
        floor_load * 100.0,
        bus.stats().load_run * 100.0,
        bus.stats().max_queue_latency_ns / 1000,
    );
    // The same frames at the same rates (checked exactly above), so the only difference is
    // the stuffing: the schedule counts every frame at its worst case (~18.6 stuff bits per
    // frame here), the bus the stuff bits the actual bits need (~5 with these payloads). The
    // measured load lies between the unstuffed floor and the worst case, about 12 % (7
    // points) under the latter.
    assert!(measured_load > floor_load && measured_load <= worst_load);
    assert!(
        measured_load >= 0.85 * worst_load,
        "{measured_load} vs {worst_load}"
    );
    assert!((bus.stats().load_run - measured_load).abs() < 0.01);
    assert!(worst_load <= 0.70);
}

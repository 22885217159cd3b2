use super::*;
use handguide_protocol::can::DeviceStatus;

const HOME: [f64; 4] = [0.0, -0.45, 0.0, 0.9];

fn core() -> ArmCore {
    ArmCore::new(&RobotDescription::irl1(), ArmCoreConfig::default()).unwrap()
}

/// The core with the impedance loop closed on the host (the modules torque actuators).
fn host_loop_core() -> ArmCore {
    let cfg = ArmCoreConfig {
        impedance_loop: ImpedanceLoop::Host,
        ..ArmCoreConfig::default()
    };
    ArmCore::new(&RobotDescription::irl1(), cfg).unwrap()
}

fn gains(t: &ArmTick) -> Vec<(u8, JointGains)> {
    t.frames
        .iter()
        .filter_map(|f| match decode_any(f) {
            Ok(AnyFrame::JointGains(n, g)) => Some((n.get(), g)),
            _ => None,
        })
        .collect()
}

fn node(n: u8) -> NodeId {
    NodeId::new(n).unwrap()
}

/// Feedback of every joint of both arms at `q` (left nodes 1..=4, right 5..=8).
fn feed(c: &mut ArmCore, q: [f64; 4], enabled: bool, now: u64) {
    for base in [1u8, 5] {
        for (k, qk) in q.iter().enumerate() {
            let fb = JointFeedback {
                position_rad: *qk,
                velocity_radps: 0.0,
                torque_nm: 0.1,
                status: DeviceStatus {
                    enabled,
                    ..DeviceStatus::default()
                },
            };
            c.on_can_frame(&fb.encode(node(base + k as u8)).unwrap(), now);
        }
    }
}

fn heartbeat(c: &mut ArmCore, state: NodeState, fault: FaultCode, counter: u8, now: u64) {
    for n in 1..=8 {
        let hb = Heartbeat {
            state,
            fault,
            counter,
        };
        c.on_can_frame(&hb.encode(node(n)).unwrap(), now);
    }
}

fn commands(t: &ArmTick) -> Vec<(u8, JointCommand)> {
    t.frames
        .iter()
        .filter_map(|f| match decode_any(f) {
            Ok(AnyFrame::JointCommand(n, c)) => Some((n.get(), c)),
            _ => None,
        })
        .collect()
}

fn estop(action: EStopAction) -> EStop {
    EStop {
        header: Header::new(NodeName::new("op").unwrap(), 0, 0),
        action,
        reason: String::new(),
    }
}

/// Ticks every millisecond from `from` up to the next exchange tick; no tick before it may
/// send a node command. That tick and its time.
fn next_exchange(c: &mut ArmCore, from: u64) -> (ArmTick, u64) {
    let mut now = from;
    loop {
        let t = c.tick(now);
        if t.exchanged {
            return (t, now);
        }
        assert!(
            node_commands(&t).is_empty(),
            "a node command off the exchange"
        );
        now += MS;
    }
}

fn node_commands(t: &ArmTick) -> Vec<NodeCommand> {
    t.frames
        .iter()
        .filter_map(|f| match decode_any(f) {
            Ok(AnyFrame::NodeCommand(c)) => Some(c),
            _ => None,
        })
        .collect()
}

/// Ticks from `now` every 1 ms to the next CAN exchange and checks the left arm is stale
/// there and every joint commanded to its safe state (zero torque, off); returns its time.
fn assert_safe_at_next_exchange(c: &mut ArmCore, mut now: u64) -> u64 {
    let t = loop {
        let t = c.tick(now);
        if t.exchanged {
            break t;
        }
        now += MS;
    };
    assert_eq!(c.health(ArmSide::Left), Some(ArmHealth::Stale));
    assert!(
        commands(&t)
            .iter()
            .all(|(_, c)| !c.enable && c.torque_nm == 0.0),
        "{:?}",
        commands(&t)
    );
    now
}

#[test]
fn no_feedback_means_safe_state_and_no_joint_state() {
    let mut c = core();
    let t = c.tick(0);
    assert!(t.exchanged);
    let cmds = commands(&t);
    assert_eq!(cmds.len(), 8);
    assert!(cmds.iter().all(|(_, c)| !c.enable && c.torque_nm == 0.0));
    assert!(t.joint_states.is_empty());
    assert_eq!(c.health(ArmSide::Left), Some(ArmHealth::Stale));
    // The heartbeat and zero gains go out at 10 Hz.
    let hb = t
        .frames
        .iter()
        .filter(|f| matches!(decode_any(f), Ok(AnyFrame::Heartbeat(n, _)) if n == TORSO_HOST))
        .count();
    assert_eq!(hb, 1);
}

#[test]
fn fresh_feedback_commands_impedance_at_the_exchange_rate_and_publishes_each_set_once() {
    // The host closes the loop here: the command is the whole law.
    let mut c = host_loop_core();
    let mut now = 0;
    let mut q = HOME;
    q[0] = 0.1; // pan pushed 0.1 rad: the 10 N·m/rad spring answers −1 N·m (plus gravity 0)
    let (mut exchanges, mut states, mut heartbeats) = (0, 0, 0);
    for k in 0..1000u64 {
        if k % 5 == 2 {
            feed(&mut c, q, true, now);
        }
        if k.is_multiple_of(100) {
            heartbeat(
                &mut c,
                NodeState::Operational,
                FaultCode::None,
                (k / 100) as u8,
                now,
            );
        }
        let t = c.tick(now);
        let cmds = commands(&t);
        if t.exchanged {
            exchanges += 1;
            assert_eq!(cmds.len(), 8);
            if k > 5 {
                assert!(cmds.iter().all(|(_, c)| c.enable), "tick {k}");
                let pan = cmds.iter().find(|(n, _)| *n == 1).unwrap().1;
                assert!((pan.torque_nm + 1.0).abs() < 2e-3, "{pan:?}");
            }
        } else {
            assert!(cmds.is_empty());
        }
        heartbeats += t
            .frames
            .iter()
            .filter(|f| matches!(decode_any(f), Ok(AnyFrame::Heartbeat(..))))
            .count();
        states += t.joint_states.len();
        for js in &t.joint_states {
            assert_eq!(js.position_rad.len(), 4);
            assert!((js.position_rad[0] - 0.1).abs() < 1e-4);
        }
        now += MS;
    }
    // 1 s at 1 kHz: 200 exchanges, 200 feedback sets × 2 arms, 10 heartbeats.
    assert_eq!(exchanges, 200);
    assert_eq!(states, 400);
    assert_eq!(heartbeats, 10);
    assert_eq!(c.health(ArmSide::Right), Some(ArmHealth::Following));
}

#[test]
fn with_the_loop_in_the_modules_they_get_the_gains_and_the_host_sends_gravity_alone() {
    // The same pushed pan as above: the module closes the spring (its gains say 10 N·m/rad
    // about 0 rad, 0.6 N·m·s/rad), so the host's torque is the gravity compensation, 0 for
    // the pan at home; the elbow's is gravity's alone too (against the energy-free check:
    // host total minus the module's spring and damper).
    let robot = RobotDescription::irl1();
    let mut c = core();
    assert_eq!(c.config().impedance_loop, ImpedanceLoop::Modules);
    let mut q = HOME;
    q[0] = 0.1;
    // Tick 0 sends every joint's gains with the first commands.
    let first = c.tick(0);
    let g = gains(&first);
    assert_eq!(g.len(), 8);
    for (n, got) in &g {
        let side = if *n <= 4 {
            &robot.arms.left
        } else {
            &robot.arms.right
        };
        let imp = side.joints[usize::from((*n - 1) % 4)].impedance;
        assert!(
            (got.stiffness_nm_per_rad - imp.stiffness_nm_per_rad).abs() < 1e-9,
            "{n}"
        );
        assert!(
            (got.damping_nms_per_rad - imp.damping_nms_per_rad).abs() < 1e-9,
            "{n}"
        );
        assert!((got.reference_rad - imp.neutral_rad).abs() < 1e-9, "{n}");
    }
    let mut host = host_loop_core();
    host.tick(0);
    let (mut now, mut refreshes) = (MS, 0);
    for k in 1..300u64 {
        if k % 5 == 2 {
            feed(&mut c, q, true, now);
            feed(&mut host, q, true, now);
        }
        if k.is_multiple_of(100) {
            for core in [&mut c, &mut host] {
                heartbeat(core, NodeState::Operational, FaultCode::None, 1, now);
            }
        }
        let (t, h) = (c.tick(now), host.tick(now));
        refreshes += usize::from(!gains(&t).is_empty());
        assert!(gains(&h).iter().all(|(_, g)| *g == JointGains::default()));
        if t.exchanged && k > 5 {
            for ((n, cmd), (_, whole)) in commands(&t).iter().zip(commands(&h)) {
                assert!(cmd.enable);
                let (side, j) = if *n <= 4 {
                    (&robot.arms.left, n - 1)
                } else {
                    (&robot.arms.right, n - 5)
                };
                let imp = side.joints[usize::from(j)].impedance;
                let spring = imp.stiffness_nm_per_rad * (imp.neutral_rad - q[usize::from(j)]);
                // The torque frame's resolution is 1e-3 N·m.
                assert!(
                    (cmd.torque_nm + spring - whole.torque_nm).abs() < 2e-3,
                    "node {n}"
                );
            }
            let pan = commands(&t)[0].1;
            assert!(pan.torque_nm.abs() < 1e-3, "{pan:?}");
        }
        now += MS;
    }
    // Refreshed at 10 Hz: at 100 and 200 ms.
    assert_eq!(refreshes, 2);
    // A gain changed goes out with the next exchange, not before it (the tick's promise);
    // away from the 10 Hz refresh (the next is at 400 ms).
    while now < 320 * MS {
        c.tick(now);
        now += MS;
    }
    c.set_param(
        "impedance.left.shoulder_pan.stiffness_nm_per_rad",
        &ParamValue::F64(12.5),
    )
    .unwrap();
    assert!(
        c.set_param(
            "impedance.left.shoulder_pan.stiffness_nm_per_rad",
            &ParamValue::F64(-1.0)
        )
        .is_err()
    );
    loop {
        let t = c.tick(now);
        now += MS;
        if !t.exchanged {
            assert!(gains(&t).is_empty());
            continue;
        }
        let g = gains(&t);
        assert_eq!(g.len(), 4, "the left arm's joints");
        assert_eq!(g[0].0, 1);
        assert!((g[0].1.stiffness_nm_per_rad - 12.5).abs() < 1e-9);
        break;
    }
}

#[test]
fn a_joint_range_the_gains_frame_cannot_carry_is_refused_at_start_up_with_the_modules_loop() {
    let mut robot = RobotDescription::irl1();
    robot.arms.left.joints[2].limits.max_rad = 3.5;
    let e = ArmCore::new(&robot, ArmCoreConfig::default()).unwrap_err();
    assert!(
        e.contains("left arm joint") && e.contains("impedance_loop"),
        "{e}"
    );
    let host = ArmCoreConfig {
        impedance_loop: ImpedanceLoop::Host,
        ..ArmCoreConfig::default()
    };
    assert!(ArmCore::new(&robot, host).is_ok());
}

#[test]
fn stale_feedback_drops_the_arm_to_its_safe_state() {
    let mut c = core();
    feed(&mut c, HOME, true, 0);
    assert_eq!(c.tick(0).joint_states.len(), 2);
    // 20 ms later still fresh (no new set: no joint state), 21 ms stale.
    let t = c.tick(20 * MS);
    assert!(t.joint_states.is_empty());
    assert_eq!(c.health(ArmSide::Left), Some(ArmHealth::Following));
    let now = assert_safe_at_next_exchange(&mut c, 21 * MS);
    // Not enabled yet (module just started): torques go out, no joint state.
    feed(&mut c, HOME, false, now);
    let t = c.tick(now);
    assert_eq!(c.health(ArmSide::Left), Some(ArmHealth::Enabling));
    assert!(t.joint_states.is_empty());
}

#[test]
fn silent_or_faulted_devices_and_the_estop() {
    let mut c = core();
    c.tick(0);
    heartbeat(&mut c, NodeState::Operational, FaultCode::None, 0, 0);
    feed(&mut c, HOME, true, 299 * MS);
    c.tick(299 * MS);
    assert_eq!(c.health(ArmSide::Left), Some(ArmHealth::Following));
    feed(&mut c, HOME, true, 301 * MS);
    c.tick(301 * MS);
    assert_eq!(c.health(ArmSide::Left), Some(ArmHealth::DeviceSilent));
    assert_eq!(c.counters().get(names::CAN_DEVICE_SILENT), 8);

    // A module faulted by host silence is reset and started, once per second, on the next
    // exchange tick.
    let now = 400 * MS;
    heartbeat(&mut c, NodeState::Fault, FaultCode::CommandTimeout, 1, now);
    feed(&mut c, HOME, false, now);
    let (t, at) = next_exchange(&mut c, now);
    assert!(at < now + 5 * MS);
    assert_eq!(c.health(ArmSide::Left), Some(ArmHealth::DeviceFault));
    let nc = node_commands(&t);
    assert_eq!(nc.len(), 16);
    assert_eq!(nc[0].action, NodeAction::ResetFault);
    assert_eq!(nc[1].action, NodeAction::Start);
    feed(&mut c, HOME, false, at + MS);
    assert!(node_commands(&next_exchange(&mut c, at + MS).0).is_empty());
    // Another fault is only reported.
    let mut c2 = core();
    heartbeat(&mut c2, NodeState::Fault, FaultCode::OverCurrent, 0, 0);
    feed(&mut c2, HOME, true, 0);
    assert!(node_commands(&c2.tick(0)).is_empty());
    assert_eq!(c2.health(ArmSide::Right), Some(ArmHealth::DeviceFault));

    // E-stop: safe state, stop frames, no joint state; reset starts the modules again.
    let mut c = core();
    feed(&mut c, HOME, true, 0);
    c.on_estop(&estop(EStopAction::Engage));
    let t = c.tick(0);
    assert!(t.joint_states.is_empty());
    assert!(commands(&t).iter().all(|(_, c)| !c.enable));
    assert!(
        node_commands(&t)
            .iter()
            .all(|n| n.action == NodeAction::Stop)
    );
    assert!(node_commands(&t).len() >= 8);
    c.on_estop(&estop(EStopAction::Reset));
    feed(&mut c, HOME, true, MS);
    let (t, _) = next_exchange(&mut c, MS);
    assert_eq!(node_commands(&t).len(), 8);
    assert!(
        node_commands(&t)
            .iter()
            .all(|n| n.action == NodeAction::Start)
    );
    // The started modules get their gains with the start.
    assert_eq!(gains(&t).len(), 8);
    assert_eq!(c.health(ArmSide::Left), Some(ArmHealth::Following));
}

/// A module that may have lost its gains (rebooted: operational, then a heartbeat that is
/// not) hears them on the next exchange, not at the next 10 Hz refresh.
#[test]
fn a_module_that_may_have_rebooted_gets_its_gains_on_the_next_exchange() {
    let mut c = core();
    let mut now = 0;
    heartbeat(&mut c, NodeState::Operational, FaultCode::None, 0, now);
    // Past the first tick's gains and away from the 10 Hz refresh.
    while now < 30 * MS {
        c.tick(now);
        now += MS;
    }
    let boot = Heartbeat {
        state: NodeState::Boot,
        fault: FaultCode::None,
        counter: 0,
    };
    c.on_can_frame(&boot.encode(node(6)).unwrap(), now);
    let (t, later) = next_exchange(&mut c, now);
    let g = gains(&t);
    assert_eq!(
        g.iter().map(|(n, _)| *n).collect::<Vec<_>>(),
        vec![5, 6, 7, 8],
        "the right arm's joints"
    );
    assert!((g[0].1.stiffness_nm_per_rad - 10.0).abs() < 1e-9);
    // Operational heartbeats change nothing, and neither does a second boot heartbeat (the
    // module was not operational in between).
    c.on_can_frame(&boot.encode(node(6)).unwrap(), later);
    heartbeat(&mut c, NodeState::Operational, FaultCode::None, 1, later);
    let (t, _) = next_exchange(&mut c, later + MS);
    assert!(gains(&t).is_empty());
}

#[test]
fn one_arm_node_and_parameters() {
    let cfg = ArmCoreConfig {
        arms: vec![ArmSide::Right],
        ..ArmCoreConfig::default()
    };
    let mut c = ArmCore::new(&RobotDescription::irl1(), cfg).unwrap();
    assert_eq!(commands(&c.tick(0)).len(), 4);
    assert_eq!(c.health(ArmSide::Left), None);
    let name = "impedance.right.elbow.stiffness_nm_per_rad";
    assert_eq!(c.get_param(name), Some(ParamValue::F64(5.0)));
    assert!(c.set_param(name, &ParamValue::F64(-1.0)).is_err());
    assert!(c.set_param(name, &ParamValue::F64(7.0)).is_ok());
    assert_eq!(c.get_param(name), Some(ParamValue::F64(7.0)));
    assert!(
        c.set_param("impedance.right.elbow.reference_rad", &ParamValue::F64(3.0))
            .is_err()
    );
    assert!(c.get_param("impedance.left.elbow.reference_rad").is_none());
    assert_eq!(c.param_names().len(), 1 + 4 * 3);
    for n in c.param_names() {
        assert!(c.get_param(&n).is_some(), "{n}");
    }
}

/// The arm's clock steps backward while it follows: feedback taken in "after" now has an
/// unknown age, so the arm drops to its safe state instead of commanding impedance torques
/// from it until the clock catches up; fresh feedback on the new time base brings it back.
#[test]
fn an_arm_whose_clock_steps_back_does_not_follow_undatable_feedback() {
    let mut c = core();
    feed(&mut c, HOME, true, 1_000 * MS);
    c.tick(1_000 * MS);
    assert_eq!(c.health(ArmSide::Left), Some(ArmHealth::Following));
    let now = assert_safe_at_next_exchange(&mut c, 500 * MS) + MS;
    feed(&mut c, HOME, true, now);
    c.tick(now);
    assert_eq!(c.health(ArmSide::Left), Some(ArmHealth::Following));
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig { cases: 64, ..Default::default() })]

    /// `quiet_until_ns` is a promise: whatever the core hears after a tick (feedback in
    /// either state, faults that call for a reset, heartbeats, e-stops and their resets, bus
    /// errors), no tick before it sends a frame; with ticks further apart than the period
    /// too. Checked against the frames the core then sends, not against its formula. With
    /// ticks every period it covers every tick but the exchanges and the heartbeats' (the
    /// lockstep simulation's saving is real).
    #[test]
    fn no_frame_goes_out_before_the_promised_time(
        script in proptest::collection::vec((0u8..8, proptest::prelude::any::<bool>()), 400),
        irregular in proptest::prelude::any::<bool>(),
    ) {
        let mut c = core();
        let mut promised = 0u64;
        let mut now = 0u64;
        let mut quiet = 0u32;
        let mut sent = 0u32;
        for (i, (event, flag)) in script.iter().enumerate() {
            match event {
                0 => feed(&mut c, HOME, *flag, now),
                1 => heartbeat(&mut c, NodeState::Fault, FaultCode::CommandTimeout, i as u8, now),
                2 => heartbeat(&mut c, NodeState::Operational, FaultCode::None, i as u8, now),
                3 => c.on_estop(&estop(if *flag { EStopAction::Engage } else { EStopAction::Reset })),
                4 => c.on_can_error(*flag),
                _ => {}
            }
            let t = c.tick(now);
            if now < promised {
                proptest::prop_assert!(t.frames.is_empty(), "frames at {now} ns, promised quiet until {promised} ns");
                quiet += 1;
            }
            if !t.frames.is_empty() {
                sent += 1;
            }
            proptest::prop_assert!(t.quiet_until_ns > now);
            promised = promised.max(t.quiet_until_ns);
            now += MS * if irregular { 1 + u64::from(*event % 3) } else { 1 };
        }
        proptest::prop_assert!(sent >= 20);
        if !irregular {
            // 400 ticks: 80 exchanges (the heartbeats fall on exchange ticks here).
            proptest::prop_assert_eq!(quiet, 320);
        }
    }
}

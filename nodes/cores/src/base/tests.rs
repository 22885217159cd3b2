use super::*;
use handguide_protocol::can::DeviceFrame;

const P: u64 = 10 * MS;

fn core() -> BaseCore {
    let robot = RobotDescription::irl1();
    BaseCore::new(&robot, BaseCoreConfig::for_robot(&robot).unwrap()).unwrap()
}

fn cmd(source: CmdSource, seq: u64, stamp: u64, x: f64, w: f64) -> CmdVel {
    CmdVel {
        header: Header::new(NodeName::new(source.as_str()).unwrap(), seq, stamp),
        source,
        x_mps: x,
        y_mps: 0.0,
        yaw_radps: w,
    }
}

fn estop(action: EStopAction, stamp: u64) -> EStop {
    EStop {
        header: Header::new(NodeName::new("op").unwrap(), 0, stamp),
        action,
        reason: String::new(),
    }
}

/// Every output is finite, inside the wheel's limits, and its frame decodes back to it.
fn assert_safe(c: &BaseCore, out: &BaseOutput) {
    let robot = RobotDescription::irl1();
    for (i, (cmd, w)) in out.commands.iter().zip(&robot.base.wheels).enumerate() {
        assert!(
            cmd.steer_rad.is_finite() && cmd.drive_mps.is_finite(),
            "{out:?}"
        );
        assert!((w.steer_min_rad..=w.steer_max_rad).contains(&cmd.steer_rad));
        assert!(cmd.drive_mps.abs() <= w.max_drive_speed_mps);
        let (node, back) = WheelCommand::decode(&out.frames[i]).unwrap();
        assert_eq!(node.get(), w.can_node);
        assert!((back.drive_mps - cmd.drive_mps).abs() <= 1e-4);
    }
    assert!(msg::Message::validate(&c.state()).is_ok());
}

fn max_speed(out: &BaseOutput) -> f64 {
    out.commands
        .iter()
        .map(|c| c.drive_mps.abs())
        .fold(0.0, f64::max)
}

/// One step with every wheel module heard just before it (feedback, and a heartbeat every
/// 100 ms): the bus of a base whose modules are all there.
fn step(c: &mut BaseCore, t: u64) -> BaseOutput {
    feed_wheels(c, t, &[]);
    c.step(t)
}

/// Drives `c` with a command every 20 ms from `t0` for `n` ticks; returns the time.
fn drive(c: &mut BaseCore, t0: u64, n: u64, x: f64, w: f64) -> u64 {
    let mut t = t0;
    for k in 0..n {
        if k % 2 == 0 {
            c.on_cmd(&cmd(CmdSource::Guide, t / P, t, x, w), t);
        }
        let out = step(c, t);
        assert_safe(c, &out);
        t += P;
    }
    t
}

#[test]
fn starts_stopped_and_never_moves_without_commands() {
    let mut c = core();
    for k in 0..100 {
        let out = step(&mut c, k * P);
        assert_safe(&c, &out);
        assert_eq!(max_speed(&out), 0.0);
        assert_eq!(out.mode, SteeringMode::Stopped);
        assert_eq!(out.active_source, None);
    }
    assert_eq!(c.counters().get(names::WATCHDOG_TRIPS), 0);
}

#[test]
fn watchdog_stops_within_the_bound_from_full_speed_at_every_phase() {
    let robot = RobotDescription::irl1();
    let cfg = BaseCoreConfig::for_robot(&robot).unwrap();
    assert_eq!(cfg.stop_bound_ns(), 160 * MS);
    let mut worst = 0;
    // The last command lands at every millisecond phase of the control period, at full
    // speed with a turn (the fastest wheel is well above the body's 0.45 m/s).
    for phase_ms in 0..10u64 {
        let mut c = BaseCore::new(&robot, cfg.clone()).unwrap();
        let t = drive(&mut c, 0, 200, 0.45, 0.3);
        let out = step(&mut c, t);
        let headings = out.commands.map(|w| w.steer_rad);
        assert!(max_speed(&out) > 0.4, "{out:?}");
        let t_last = t + phase_ms * MS;
        c.on_cmd(&cmd(CmdSource::Guide, 1000, t_last, 0.45, 0.3), t_last);
        let mut now = t + P;
        let zero_at = loop {
            let out = step(&mut c, now);
            assert_safe(&c, &out);
            assert_eq!(out.commands.map(|w| w.steer_rad), headings, "headings kept");
            if max_speed(&out) == 0.0 {
                break now;
            }
            now += P;
            assert!(now < t_last + STOP_BOUND_NS, "no stop within 200 ms");
        };
        let latency = zero_at - t_last;
        assert!(latency <= cfg.stop_bound_ns(), "{latency}");
        worst = worst.max(latency);
        assert_eq!(c.counters().get(names::WATCHDOG_TRIPS), 1);
        // Stopped afterwards, headings kept, until a fresh command.
        for _ in 0..20 {
            now += P;
            let out = step(&mut c, now);
            assert_eq!(max_speed(&out), 0.0);
            assert_eq!(out.commands.map(|w| w.steer_rad), headings);
            assert_eq!(out.mode, SteeringMode::Stopped);
        }
    }
    println!(
        "core watchdog: worst last-command-to-zero {} ms",
        worst / MS
    );
}

#[test]
fn a_late_message_cannot_extend_its_own_life() {
    let mut c = core();
    let t = drive(&mut c, 0, 100, 0.3, 0.0);
    // Stamped 90 ms ago (fresh by the 100 ms window), received now: it counts from its stamp.
    c.on_cmd(&cmd(CmdSource::Guide, 999, t - 90 * MS, 0.3, 0.0), t);
    let mut now = t;
    loop {
        let out = step(&mut c, now);
        if max_speed(&out) == 0.0 {
            break;
        }
        now += P;
    }
    assert!(now - (t - 90 * MS) <= c.config().stop_bound_ns());
}

#[test]
fn priority_and_per_source_freshness() {
    let mut c = core();
    let mut t = 0;
    for k in 0..50 {
        feed_wheels(&mut c, t, &[]);
        c.on_cmd(&cmd(CmdSource::Guide, k, t, 0.3, 0.0), t);
        c.on_cmd(&cmd(CmdSource::Scripted, k, t, -0.3, 0.0), t);
        if k < 20 {
            c.on_cmd(&cmd(CmdSource::Teleop, k, t, 0.0, 0.2), t);
        }
        let out = step(&mut c, t);
        let expect = if k < 20 || t < 20 * P + 100 * MS {
            CmdSource::Teleop
        } else {
            CmdSource::Guide
        };
        assert_eq!(out.active_source, Some(expect), "k={k}");
        t += P;
    }
}

#[test]
fn estop_latches_and_reset_needs_newer_commands() {
    let mut c = core();
    let mut t = drive(&mut c, 0, 100, 0.3, 0.0);
    let headings = step(&mut c, t).commands.map(|w| w.steer_rad);
    c.on_estop(&estop(EStopAction::Engage, t));
    let out = step(&mut c, t);
    assert_eq!(max_speed(&out), 0.0, "zero in the same step");
    assert!(out.commands.iter().all(|w| !w.enable));
    assert_eq!(out.mode, SteeringMode::EStopped);
    assert_eq!(out.commands.map(|w| w.steer_rad), headings);
    // Commands keep coming: ignored while latched, for as long as it takes.
    for k in 0..100 {
        t += P;
        c.on_cmd(&cmd(CmdSource::Guide, 500 + k, t, 0.3, 0.0), t);
        let out = step(&mut c, t);
        assert_eq!(max_speed(&out), 0.0);
        assert!(c.state().estop_latched);
    }
    // Reset at t: a command stamped before it is refused even if received after.
    let t_reset = t;
    c.on_estop(&estop(EStopAction::Reset, t_reset));
    c.on_cmd(&cmd(CmdSource::Guide, 700, t_reset - MS, 0.3, 0.0), t_reset);
    for _ in 0..10 {
        t += P;
        let out = step(&mut c, t);
        assert_eq!(max_speed(&out), 0.0);
        assert_eq!(out.mode, SteeringMode::Stopped);
    }
    t = drive(&mut c, t, 20, 0.3, 0.0);
    assert!(
        max_speed(&step(&mut c, t)) > 0.0,
        "fresh commands move it again"
    );
    assert_eq!(c.counters().get("cmd_vel.older_than_reset"), 1);
}

#[test]
fn non_finite_and_huge_commands_never_reach_the_wheels() {
    let mut c = core();
    let mut t = 0;
    let wild = [f64::NAN, f64::INFINITY, -f64::INFINITY, 1e300, -1e300, 5.0];
    for k in 0..300u64 {
        let v = wild[(k % 6) as usize];
        let mut m = cmd(CmdSource::Guide, k, t, v, 0.0);
        m.y_mps = wild[((k + 1) % 6) as usize];
        m.yaw_radps = wild[((k + 2) % 6) as usize];
        c.on_cmd(&m, t);
        let out = step(&mut c, t);
        assert_safe(&c, &out);
        t += P;
    }
}

#[test]
fn adopts_measured_headings_before_moving() {
    let mut c = core();
    let robot = RobotDescription::irl1();
    for (i, w) in robot.base.wheels.iter().enumerate() {
        let fb = WheelFeedback {
            steer_rad: 0.1 * (i as f64 + 1.0),
            ..WheelFeedback::default()
        };
        c.on_can_frame(&fb.encode(NodeId::new(w.can_node).unwrap()).unwrap());
    }
    let out = c.step(0);
    for (i, w) in out.commands.iter().enumerate() {
        assert!((w.steer_rad - 0.1 * (i as f64 + 1.0)).abs() < 1e-12);
        assert_eq!(w.drive_mps, 0.0);
    }
    c.on_can_frame(
        &CanFrame::new(handguide_protocol::can::CanId::new(0x209).unwrap(), &[1]).unwrap(),
    );
    assert_eq!(c.counters().get(names::CAN_RX_INVALID), 1);
}

#[test]
fn config_validation_keeps_the_bound() {
    let robot = RobotDescription::irl1();
    let ok = BaseCoreConfig::for_robot(&robot).unwrap();
    assert!(ok.validate().is_ok());
    let bad = |f: &dyn Fn(&mut BaseCoreConfig)| {
        let mut c = ok.clone();
        f(&mut c);
        c.validate().is_err()
    };
    assert!(bad(&|c| c.watchdog_ns = 201 * MS));
    assert!(bad(&|c| c.watchdog_ns = 0));
    assert!(bad(&|c| c.watchdog_ns = 150 * MS));
    assert!(bad(&|c| c.stop_ramp_ns = 100 * MS));
    assert!(bad(&|c| c.stop_ramp_ns = MS));
    assert!(bad(&|c| c.source_timeout_ns[1] = 150 * MS));
    assert!(bad(&|c| c.period_ns = 0));
    // Found by tests/fuzz_files.rs (`stop_ramp_ms = 0x7fffffffffffffff`): the sum must not
    // wrap under the bound.
    assert!(bad(&|c| c.stop_ramp_ns = u64::MAX));
    assert!(bad(&|c| c.stop_ramp_ns = u64::MAX - 100 * MS));
    assert!(bad(&|c| c.watchdog_ns = u64::MAX));
    let mut fast = ok.clone();
    fast.watchdog_ns = 120 * MS;
    fast.stop_ramp_ns = 60 * MS;
    fast.source_timeout_ns = [120 * MS; 4];
    assert!(fast.validate().is_ok());
}

/// Every wheel module's feedback (measured speed = last command) and, every 100 ms, its
/// heartbeat, except the modules in `silent`.
fn feed_wheels(c: &mut BaseCore, t: u64, silent: &[u8]) {
    let robot = RobotDescription::irl1();
    for w in &robot.base.wheels {
        if silent.contains(&w.can_node) {
            continue;
        }
        let node = NodeId::new(w.can_node).unwrap();
        c.on_can_frame(&WheelFeedback::default().encode(node).unwrap());
        if t.is_multiple_of(100 * MS) {
            let hb = Heartbeat {
                counter: (t / (100 * MS)) as u8,
                ..Heartbeat::default()
            };
            c.on_can_frame(&hb.encode(node).unwrap());
        }
    }
}

/// Drives at 0.3 m/s with all modules talking from `t0` for `n` periods; returns the time.
fn drive_with_wheels(c: &mut BaseCore, t0: u64, n: u64, silent: &[u8]) -> (u64, Vec<BaseOutput>) {
    drive_fed(c, t0, n, |c, t| feed_wheels(c, t, silent))
}

/// Drives at 0.3 m/s from `t0` for `n` periods, `feed` giving the wheel modules' frames
/// before each step; returns the time and every step's output.
fn drive_fed(
    c: &mut BaseCore,
    t0: u64,
    n: u64,
    mut feed: impl FnMut(&mut BaseCore, u64),
) -> (u64, Vec<BaseOutput>) {
    let mut t = t0;
    let mut outs = Vec::new();
    for _ in 0..n {
        feed(c, t);
        c.on_cmd(&cmd(CmdSource::Guide, t / P, t, 0.3, 0.0), t);
        let out = c.step(t);
        assert_safe(c, &out);
        outs.push(out);
        t += P;
    }
    (t, outs)
}

#[test]
fn a_silent_wheel_module_stops_every_wheel_and_latches_until_a_reset() {
    let robot = RobotDescription::irl1();
    let timeout = BaseCoreConfig::for_robot(&robot).unwrap().wheel_timeout_ns;
    assert_eq!(timeout, 300 * MS);
    let mut c = core();
    let (t, outs) = drive_with_wheels(&mut c, 0, 200, &[]);
    assert!(max_speed(outs.last().unwrap()) > 0.25);
    assert_eq!(c.wheel_fault(), None);
    // Wheel module 3 (the base's third node in the description) falls silent at t; fresh
    // commands keep coming.
    let dead = robot.base.wheels[2].can_node;
    let (t2, outs) = drive_with_wheels(&mut c, t, 60, &[dead]);
    let first_zero = outs.iter().position(|o| max_speed(o) == 0.0).unwrap();
    let fault_at = outs
        .iter()
        .position(|o| o.new_wheel_fault.is_some())
        .unwrap();
    assert_eq!(first_zero, fault_at, "zero speed in the step that latches");
    // Last heard at step t − P; noticed at the first step more than 300 ms after that.
    let noticed_ns = fault_at as u64 * P + P;
    assert!(
        noticed_ns > timeout && noticed_ns <= timeout + P,
        "{noticed_ns}"
    );
    match outs[fault_at].new_wheel_fault {
        Some(WheelFault::Silent { node, silent_ns }) => {
            assert_eq!(node.get(), dead);
            assert!(silent_ns > timeout);
        }
        f => panic!("{f:?}"),
    }
    assert!(outs[..fault_at].iter().all(|o| max_speed(o) > 0.25));
    for o in &outs[fault_at..] {
        assert_eq!(max_speed(o), 0.0);
        assert_eq!(o.mode, SteeringMode::Stopped);
        assert_eq!(o.active_source, None);
        assert!(
            o.commands.iter().all(|w| w.enable),
            "power stages on: modules brake"
        );
    }
    assert_eq!(c.counters().get(names::CAN_DEVICE_SILENT), 1);
    assert_eq!(c.counters().get(WHEEL_FAULTS), 1);
    assert!(c.counters().get("cmd_vel.ignored_wheel_fault") > 0);

    // The module comes back: still latched (commands keep being ignored).
    let (t3, outs) = drive_with_wheels(&mut c, t2, 30, &[]);
    assert!(outs.iter().all(|o| max_speed(o) == 0.0));
    assert!(c.wheel_fault().is_some());
    // A reset while a module is silent is refused ...
    let mut c2 = c.clone();
    let (_, _) = drive_with_wheels(&mut c2, t3, 40, &[dead]);
    c2.on_estop(&estop(EStopAction::Reset, t3 + 400 * MS));
    assert!(c2.wheel_fault().is_some());
    assert_eq!(c2.counters().get(WHEEL_FAULT_RESET_REFUSED), 1);
    // ... with all modules heard, it clears the latch; commands stamped before it still do
    // not move the base, fresh ones do.
    c.on_estop(&estop(EStopAction::Reset, t3));
    assert_eq!(c.wheel_fault(), None);
    c.on_cmd(&cmd(CmdSource::Guide, 1, t3 - P, 0.3, 0.0), t3);
    feed_wheels(&mut c, t3, &[]);
    assert_eq!(max_speed(&c.step(t3)), 0.0);
    let (_, outs) = drive_with_wheels(&mut c, t3 + P, 100, &[]);
    assert!(max_speed(outs.last().unwrap()) > 0.25);
    assert_eq!(c.counters().get(WHEEL_FAULTS), 1);
}

#[test]
fn a_wheel_module_never_heard_is_reported_missing_and_the_base_never_drives() {
    let robot = RobotDescription::irl1();
    let timeout = BaseCoreConfig::for_robot(&robot).unwrap().wheel_timeout_ns;
    let missing = robot.base.wheels[3].can_node;
    let mut c = core();
    let mut t = 0;
    // Three modules talk, the fourth never does: fresh commands all along are not obeyed.
    let fault_at = loop {
        feed_wheels(&mut c, t, &[missing]);
        c.on_cmd(&cmd(CmdSource::Guide, t / P, t, 0.3, 0.0), t);
        let out = c.step(t);
        assert_safe(&c, &out);
        assert_eq!(max_speed(&out), 0.0, "t = {} ms", t / MS);
        assert_eq!(out.active_source, None);
        if let Some(f) = out.new_wheel_fault {
            assert_eq!(
                f,
                WheelFault::Missing {
                    node: NodeId::new(missing).unwrap()
                }
            );
            break t;
        }
        t += P;
        assert!(t <= 2 * timeout, "never reported missing");
    };
    assert!(fault_at > timeout && fault_at <= timeout + P, "{fault_at}");
    let state = c.state();
    assert_eq!(
        state.wheel_fault,
        Some(msg::WheelFaultState {
            kind: msg::WheelFaultKind::Missing,
            can_node: Some(missing),
        })
    );
    assert!(msg::Message::validate(&state).is_ok());
    assert_eq!(c.counters().get(WHEEL_MISSING), 1);
    assert_eq!(c.wheel_fault(), None, "reported, not latched");
    assert!(c.counters().get(IGNORED_WHEELS_UNHEARD) >= 30);
    // Still missing: reported once, and still nothing driven.
    for _ in 0..20 {
        t += P;
        feed_wheels(&mut c, t, &[missing]);
        c.on_cmd(&cmd(CmdSource::Guide, t / P, t, 0.3, 0.0), t);
        let out = c.step(t);
        assert_eq!(max_speed(&out), 0.0);
        assert_eq!(out.new_wheel_fault, None);
    }
    assert_eq!(c.counters().get(WHEEL_MISSING), 1);
    // Plugged in at last: heard, the report clears, and the next fresh commands drive (no
    // reset needed: nothing was obeyed before, and a first appearance is a start-up).
    let t = drive(&mut c, t + P, 100, 0.3, 0.0);
    assert!(max_speed(&step(&mut c, t)) > 0.25);
    assert_eq!(c.state().wheel_fault, None);
    assert_eq!(c.counters().get(WHEEL_FAULTS), 0);

    // A module that is only late (heard within the timeout of the start) is no fault: the
    // base waits for it, then drives.
    let mut c = core();
    let mut t = 0;
    let mut outs = Vec::new();
    for _ in 0..100 {
        let silent: &[u8] = if t < 200 * MS { &[missing] } else { &[] };
        feed_wheels(&mut c, t, silent);
        c.on_cmd(&cmd(CmdSource::Guide, t / P, t, 0.3, 0.0), t);
        outs.push((t, c.step(t)));
        t += P;
    }
    assert!(outs.iter().all(|(_, o)| o.new_wheel_fault.is_none()));
    assert!(
        outs.iter()
            .all(|(t, o)| *t >= 200 * MS || max_speed(o) == 0.0)
    );
    assert!(max_speed(&outs.last().unwrap().1) > 0.25);
}

/// Feedback of every module for a body moving straight ahead at `v_mps` (wheels at 0 rad,
/// every contact point at `v_mps`), and a heartbeat every 100 ms.
fn feed_straight(c: &mut BaseCore, t: u64, v_mps: f64) {
    let robot = RobotDescription::irl1();
    for w in &robot.base.wheels {
        let node = NodeId::new(w.can_node).unwrap();
        let fb = WheelFeedback {
            steer_rad: 0.0,
            drive_mps: v_mps,
            ..WheelFeedback::default()
        };
        c.on_can_frame(&fb.encode(node).unwrap());
        if t.is_multiple_of(100 * MS) {
            c.on_can_frame(&Heartbeat::default().encode(node).unwrap());
        }
    }
}

#[test]
fn odometry_integrates_only_fresh_feedback_and_says_when_it_is_held() {
    use msg::OdometryStatus as S;
    let v = 0.3;
    let mut c = core();
    assert_eq!(c.state().odometry, Some(S::NoFeedback));
    c.step(0);
    assert_eq!(c.state().odometry, Some(S::NoFeedback));
    // 1 s of feedback of a body rolling straight at 0.3 m/s: the pose advances v·t (rigid
    // motion), integrated from the first step with feedback on.
    let mut t = P;
    for _ in 0..100 {
        feed_straight(&mut c, t, v);
        c.step(t);
        assert_eq!(c.state().odometry, Some(S::Tracking));
        t += P;
    }
    let x_fresh = c.state().pose.x_m;
    assert!((x_fresh - v * 0.99).abs() < 1e-3, "x {x_fresh}");
    assert!((c.state().twist.x_mps - v).abs() < 1e-3);
    // The modules fall silent (for less than the wheel timeout): the last feedback still says
    // 0.3 m/s, but after the age limit the pose holds and the twist reads zero.
    let max_age = c.config().odometry_max_age_ns;
    let silent_from = t;
    let mut held_at = None;
    for _ in 0..20 {
        c.step(t);
        let st = c.state();
        if st.odometry == Some(S::Stale) && held_at.is_none() {
            held_at = Some(t);
            assert_eq!(st.twist.x_mps, 0.0);
        }
        t += P;
    }
    let held_at = held_at.expect("odometry never held");
    // The last feedback was taken in at `silent_from - P`; held at the first step past the age.
    assert!(held_at - (silent_from - P) > max_age && held_at - (silent_from - P) <= max_age + P);
    let x_held = c.state().pose.x_m;
    assert!(
        x_held - x_fresh <= v * (max_age + P) as f64 * 1e-9 + 1e-9,
        "drifted {} m on stale feedback",
        x_held - x_fresh
    );
    assert_eq!(
        c.wheel_fault(),
        None,
        "silent for less than the wheel timeout"
    );
    assert!(c.counters().get(ODOMETRY_STALE_STEPS) > 0);
    // Feedback returns: tracking again from that step, the silent gap not integrated.
    for _ in 0..50 {
        feed_straight(&mut c, t, v);
        c.step(t);
        assert_eq!(c.state().odometry, Some(S::Tracking));
        t += P;
    }
    let x_back = c.state().pose.x_m;
    assert!(
        (x_back - x_held - v * 0.49).abs() < 1e-3,
        "{x_back} {x_held}"
    );
    let st = c.state();
    assert!(msg::Message::validate(&st).is_ok());
}

#[test]
fn bus_off_latches_a_wheel_fault() {
    // Bus-off of the base's own controller: zero speed at the next step, latched.
    let mut c = core();
    let (t, _) = drive_with_wheels(&mut c, 0, 200, &[]);
    c.on_can_error(true);
    c.on_cmd(&cmd(CmdSource::Guide, 9999, t, 0.3, 0.0), t);
    let out = c.step(t);
    assert_eq!(out.new_wheel_fault, Some(WheelFault::BusOff));
    assert_eq!(max_speed(&out), 0.0);
    assert_eq!(c.counters().get(names::CAN_BUS_OFF), 1);
    let (_, outs) = drive_with_wheels(&mut c, t + P, 50, &[]);
    assert!(outs.iter().all(|o| max_speed(o) == 0.0));
    // An error frame that is not bus-off does not stop anything.
    let mut c = core();
    let (t, _) = drive_with_wheels(&mut c, 0, 200, &[]);
    c.on_can_error(false);
    let (_, outs) = drive_with_wheels(&mut c, t, 10, &[]);
    assert!(outs.iter().all(|o| max_speed(o) > 0.25));
    // The timeout is validated.
    let robot = RobotDescription::irl1();
    let mut cfg = BaseCoreConfig::for_robot(&robot).unwrap();
    cfg.wheel_timeout_ns = 5 * MS;
    assert!(cfg.validate().is_err());
}

#[test]
fn a_wheel_module_faulted_by_host_silence_is_reset_and_started_once_a_second() {
    let robot = RobotDescription::irl1();
    let node = NodeId::new(robot.base.wheels[1].can_node).unwrap();
    let mut c = core();
    let (t, _) = drive_with_wheels(&mut c, 0, 50, &[]);
    let fault_hb = |code| Heartbeat {
        state: NodeState::Fault,
        fault: code,
        counter: 7,
    };
    let resets = |out: &BaseOutput| {
        out.frames
            .iter()
            .filter_map(|f| NodeCommand::decode(f).ok())
            .collect::<Vec<_>>()
    };
    // CommandTimeout: reset + start to that module only, then not again within a second.
    c.on_can_frame(&fault_hb(FaultCode::CommandTimeout).encode(node).unwrap());
    let out = c.step(t);
    let sent = resets(&out);
    assert_eq!(
        sent,
        [NodeAction::ResetFault, NodeAction::Start].map(|action| NodeCommand {
            action,
            target: Some(node)
        })
    );
    let at = |c: &mut BaseCore, dt: u64, code| {
        feed_wheels(c, t + dt, &[]);
        c.on_can_frame(&fault_hb(code).encode(node).unwrap());
        resets(&c.step(t + dt))
    };
    assert!(at(&mut c, 100 * MS, FaultCode::HostSilent).is_empty());
    assert!(at(&mut c, 500 * MS, FaultCode::HostSilent).is_empty());
    assert_eq!(at(&mut c, 1000 * MS, FaultCode::HostSilent).len(), 2);
    // A fault the host did not cause is not reset: it latches (see the test below).
    assert!(at(&mut c, 2100 * MS, FaultCode::OverCurrent).is_empty());
    assert_eq!(
        c.wheel_fault(),
        Some(WheelFault::Module {
            node,
            fault: FaultCode::OverCurrent
        })
    );
    assert_eq!(c.counters().get(WHEEL_FAULT_RESETS), 2);
    // Nor while the e-stop is latched.
    c.on_estop(&estop(EStopAction::Engage, t));
    assert!(at(&mut c, 2200 * MS, FaultCode::CommandTimeout).is_empty());
}

#[test]
fn run_time_limits_bound_the_wheels_and_never_exceed_the_start_envelope() {
    let mut c = core();
    let top = c.config().limits;
    let f = ParamValue::F64;
    // Every listed parameter reads back.
    for n in c.param_names() {
        assert!(c.get_param(&n).is_some(), "{n}");
    }
    // Lower the speed limit: a 1 m/s straight command drives the wheels at 0.2 m/s at most
    // (pure translation: every wheel's contact point moves at the body speed).
    c.set_param("limits.max_linear_mps", &f(0.2)).unwrap();
    let mut peak: f64 = 0.0;
    let mut t = 0;
    for k in 0..200 {
        if k % 2 == 0 {
            c.on_cmd(&cmd(CmdSource::Guide, k, t, 1.0, 0.0), t);
        }
        let out = step(&mut c, t);
        assert_safe(&c, &out);
        peak = peak.max(max_speed(&out));
        t += P;
    }
    assert!((0.19..=0.2 + 1e-9).contains(&peak), "peak {peak}");
    // Raising it back up to the start envelope is fine; above it is refused, value kept.
    c.set_param("limits.max_linear_mps", &f(top.max_linear_mps))
        .unwrap();
    let e = c
        .set_param("limits.max_linear_mps", &f(top.max_linear_mps + 0.1))
        .unwrap_err();
    assert!(matches!(e, ParamError::Refused(_)), "{e}");
    assert_eq!(
        c.get_param("limits.max_linear_mps"),
        Some(f(top.max_linear_mps))
    );
    for bad in [f64::NAN, f64::INFINITY, -1.0, 0.0] {
        assert!(c.set_param("limits.max_angular_radps", &f(bad)).is_err());
    }
    assert_eq!(
        c.get_param("limits.max_angular_radps"),
        Some(f(top.max_angular_radps))
    );
    // Wrong type, unknown name.
    assert!(matches!(
        c.set_param("steering.compensate_steer_rate", &f(1.0)),
        Err(ParamError::WrongType { .. })
    ));
    assert!(matches!(
        c.set_param("limits.nonsense", &f(1.0)),
        Err(ParamError::Unknown(_))
    ));
}

#[test]
fn a_run_time_watchdog_keeps_the_stop_bound() {
    let mut c = core();
    let f = ParamValue::F64;
    // 150 + 10 + 50 > 190 ms: refused, the old watchdog stays.
    let before = c.config().watchdog_ns;
    assert!(c.set_param("watchdog_ms", &f(150.0)).is_err());
    assert_eq!(c.config().watchdog_ns, before);
    // A shorter watchdog is taken (source timeouts follow it down) and acts: zero speed
    // within 60 + 10 + 50 ms of the last command.
    c.set_param("watchdog_ms", &f(60.0)).unwrap();
    assert!(c.config().source_timeout_ns.iter().all(|t| *t <= 60 * MS));
    let t = drive(&mut c, 0, 100, 0.3, 0.0);
    let last_cmd = t - 2 * P;
    let mut now = t;
    loop {
        let out = step(&mut c, now);
        if max_speed(&out) == 0.0 {
            break;
        }
        now += P;
        assert!(now - last_cmd <= 300 * MS, "never stopped");
    }
    assert!(now - last_cmd <= 120 * MS, "{} ms", (now - last_cmd) / MS);
    // A steering change goes through the controller's own validation.
    assert!(
        c.set_param("steering.reorientation_threshold_rad", &f(-1.0))
            .is_err()
    );
}

/// The velocity each wheel's command asks of its contact point, from the description alone
/// (contact point = steering axis + offset along the wheel's left normal).
fn contact_velocities(out: &BaseOutput) -> Vec<([f64; 2], [f64; 2])> {
    let robot = RobotDescription::irl1();
    out.commands
        .iter()
        .zip(&robot.base.wheels)
        .map(|(c, w)| {
            let (s, co) = c.steer_rad.sin_cos();
            let p = [
                w.steer_axis_xy_m[0] - s * w.contact_offset_m,
                w.steer_axis_xy_m[1] + co * w.contact_offset_m,
            ];
            (p, [c.drive_mps * co, c.drive_mps * s])
        })
        .collect()
}

#[test]
fn a_pure_yaw_command_rotates_on_the_spot_and_a_turn_while_moving_keeps_the_radius() {
    // Pure yaw, 0.3 rad/s, from teleop (the gamepad's turn stick): once the wheels have
    // steered, every contact point moves as the rigid body turning about its centre,
    // ω × p, with no translation.
    let mut c = core();
    let mut t = 0;
    let mut last = None;
    for k in 0..400u64 {
        c.on_cmd(&cmd(CmdSource::Teleop, k, t, 0.0, 0.3), t);
        let out = step(&mut c, t);
        assert_safe(&c, &out);
        last = Some(out);
        t += P;
    }
    let out = last.unwrap();
    assert_eq!(out.mode, SteeringMode::Driving, "{out:?}");
    for (p, v) in contact_velocities(&out) {
        let rigid = [-0.3 * p[1], 0.3 * p[0]];
        assert!(
            (v[0] - rigid[0]).abs() < 1e-6 && (v[1] - rigid[1]).abs() < 1e-6,
            "contact {p:?} moves {v:?}, rotation on the spot asks {rigid:?}"
        );
    }
    // A turn while translating stays governed by the 0.35 m radius: 0.1 m/s with 0.5 rad/s
    // asked becomes 0.1 / 0.35 rad/s about an ICR 0.35 m to the left.
    let mut c = core();
    let mut t = 0;
    let mut last = None;
    for k in 0..400u64 {
        c.on_cmd(&cmd(CmdSource::Guide, k, t, 0.1, 0.5), t);
        last = Some(step(&mut c, t));
        t += P;
    }
    let out = last.unwrap();
    let w = 0.1 / 0.35;
    for (p, v) in contact_velocities(&out) {
        let rigid = [0.1 - w * p[1], w * p[0]];
        assert!(
            (v[0] - rigid[0]).abs() < 1e-6 && (v[1] - rigid[1]).abs() < 1e-6,
            "contact {p:?} moves {v:?}, the radius-limited turn asks {rigid:?}"
        );
    }
}

#[test]
fn a_clock_that_jumps_never_keeps_a_command_alive_and_never_freezes_the_base() {
    // Backward by 0.5 s at full speed: every command's age is unknown, so zero speed in that
    // very step (a command received "in the future" would otherwise stay live for 0.6 s).
    let mut c = core();
    let t = drive(&mut c, 0, 200, 0.3, 0.0);
    assert!(max_speed(&step(&mut c, t)) > 0.25);
    let back = t - 500 * MS;
    let out = step(&mut c, back);
    assert_safe(&c, &out);
    assert_eq!(max_speed(&out), 0.0, "{out:?}");
    assert_eq!(c.counters().get(CLOCK_BACKWARD), 1);
    for k in 1..20 {
        assert_eq!(max_speed(&step(&mut c, back + k * P)), 0.0);
    }
    // Commands stamped on the new time base move it again: it is not frozen.
    let t = drive(&mut c, back + 20 * P, 100, 0.3, 0.0);
    assert!(max_speed(&step(&mut c, t)) > 0.25);

    // Forward by 1 s: the last command is 1 s old, the watchdog stop runs (ramp from full
    // speed, zero within the stop ramp), and fresh commands drive again.
    let fwd = t + 1_000 * MS;
    let mut now = fwd;
    while max_speed(&step(&mut c, now)) > 0.0 {
        now += P;
        assert!(
            now - fwd <= c.config().stop_ramp_ns,
            "no stop after a forward jump"
        );
    }
    assert_eq!(c.counters().get(CLOCK_BACKWARD), 1);
    let t = drive(&mut c, now + P, 100, 0.3, 0.0);
    assert!(max_speed(&step(&mut c, t)) > 0.25);
}

#[test]
fn a_base_that_was_itself_stalled_stops_and_restarts_supervision_instead_of_latching() {
    // Driving at 0.3 m/s, every module talking; then the base's own next step comes 1.2 s
    // late (its process was frozen) and, as on the bus, nothing was heard meanwhile: the
    // modules only answer a host that commands them.
    let mut c = core();
    let t = drive(&mut c, 0, 200, 0.3, 0.0);
    assert!(max_speed(&step(&mut c, t)) > 0.25);
    let late = t + 1_200 * MS;
    // A command stamped just now arrives with the first step: even so, nothing is obeyed
    // until every module has been heard anew.
    c.on_cmd(&cmd(CmdSource::Guide, late / P, late, 0.3, 0.0), late);
    let out = c.step(late);
    assert_safe(&c, &out);
    assert_eq!(max_speed(&out), 0.0, "{out:?}");
    assert_eq!(c.counters().get(OWN_STALL), 1);
    assert!(c.wheel_fault().is_none(), "its own stall latched a fault");
    assert!(c.counters().get(names::CAN_DEVICE_SILENT) == 0);
    // Three modules answer the zero commands; the fourth (node 12) does not: still nothing
    // obeyed, and after the timeout it is reported missing (not latched).
    let mut now = late;
    for _ in 0..40 {
        now += P;
        c.on_cmd(&cmd(CmdSource::Guide, now / P, now, 0.3, 0.0), now);
        feed_wheels(&mut c, now, &[12]);
        let out = c.step(now);
        assert_safe(&c, &out);
        assert_eq!(max_speed(&out), 0.0);
    }
    assert!(matches!(c.wheel_missing(), Some(WheelFault::Missing { node }) if node.get() == 12));
    assert!(c.wheel_fault().is_none());
    // Once it is heard too, fresh commands drive again without an operator's reset.
    let t = drive(&mut c, now + P, 100, 0.3, 0.0);
    assert!(max_speed(&step(&mut c, t)) > 0.25);
    assert_eq!(c.counters().get(OWN_STALL), 1);

    // A module that falls silent while the base keeps stepping is still latched.
    let mut now = t;
    for _ in 0..40 {
        now += P;
        feed_wheels(&mut c, now, &[11]);
        c.step(now);
    }
    assert!(matches!(c.wheel_fault(), Some(WheelFault::Silent { node, .. }) if node.get() == 11));
}

/// Steps with a 0.3 m/s guide command and every module talking (feedback every step, a
/// heartbeat every 100 ms); `module_faulted(t)` says whether wheel module 1's heartbeat at
/// `t` reports `BusError`.
fn drive_with_module(
    c: &mut BaseCore,
    t0: u64,
    n: u64,
    module_faulted: impl Fn(u64) -> bool,
) -> (u64, Vec<BaseOutput>) {
    let robot = RobotDescription::irl1();
    let module = robot.base.wheels[1].can_node;
    let node = NodeId::new(module).unwrap();
    drive_fed(c, t0, n, |c, t| {
        feed_wheels(c, t, &[module]);
        c.on_can_frame(&WheelFeedback::default().encode(node).unwrap());
        if t.is_multiple_of(100 * MS) {
            let hb = if module_faulted(t) {
                Heartbeat {
                    state: NodeState::Fault,
                    fault: FaultCode::BusError,
                    counter: 0,
                }
            } else {
                Heartbeat::default()
            };
            c.on_can_frame(&hb.encode(node).unwrap());
        }
    })
}

#[test]
fn a_wheel_module_in_a_fault_of_its_own_stops_the_base_until_a_reset_it_confirms() {
    let robot = RobotDescription::irl1();
    let node = NodeId::new(robot.base.wheels[1].can_node).unwrap();
    let latched = Some(WheelFault::Module {
        node,
        fault: FaultCode::BusError,
    });
    let node_commands = |out: &BaseOutput| {
        out.frames
            .iter()
            .filter_map(|f| NodeCommand::decode(f).ok())
            .collect::<Vec<_>>()
    };
    for recovers in [true, false] {
        let mut c = core();
        let (t, outs) = drive_with_module(&mut c, 0, 100, |_| false);
        assert!(max_speed(outs.last().unwrap()) > 0.25, "walking first");
        // The module faults on its own (its controller went bus-off and came back): its
        // next heartbeat says so, and the base stops every wheel in that step, latched.
        let (t, outs) = drive_with_module(&mut c, t, 30, |_| true);
        let k = outs
            .iter()
            .position(|o| o.new_wheel_fault.is_some())
            .expect("latched");
        assert_eq!(outs[k].new_wheel_fault, latched);
        assert!(k <= 10, "at its first heartbeat, step {k}");
        assert!(outs[k..].iter().all(|o| max_speed(o) == 0.0));
        assert_eq!(c.wheel_fault(), latched);
        assert_eq!(
            c.state().wheel_fault.map(|f| f.kind),
            Some(msg::WheelFaultKind::Module)
        );
        // Nothing resets a fault of its own unasked.
        assert!(outs.iter().all(|o| node_commands(o).is_empty()));
        // The operator's e-stop reset: the module is sent reset + start at the next step.
        c.on_estop(&estop(EStopAction::Reset, t));
        assert_eq!(c.counters().get(MODULE_FAULT_RESETS), 1);
        let reset_at = t;
        // Its next heartbeat may have left before the reset arrived (still `Fault`); what
        // follows is what the module really does after the reset.
        let (t, outs) =
            drive_with_module(&mut c, t, 60, |ht| ht < reset_at + 100 * MS || !recovers);
        assert_eq!(
            node_commands(&outs[0]),
            [NodeAction::ResetFault, NodeAction::Start].map(|action| NodeCommand {
                action,
                target: Some(node)
            })
        );
        assert!(
            outs[1..].iter().all(|o| node_commands(o).is_empty()),
            "once"
        );
        // Nothing is driven before two heartbeats newer than the reset have come (the one
        // sent at the reset's step, still `Fault`, and the next, 100 ms = 10 steps later).
        assert!(outs[..10].iter().all(|o| max_speed(o) == 0.0));
        if recovers {
            assert_eq!(c.wheel_fault(), None);
            assert!(max_speed(outs.last().unwrap()) > 0.25, "walking again");
            assert_eq!(c.counters().get(WHEEL_FAULT_RESET_REFUSED), 0);
        } else {
            assert!(outs.iter().all(|o| max_speed(o) == 0.0));
            assert_eq!(c.wheel_fault(), latched, "latched again");
            assert_eq!(c.counters().get(WHEEL_FAULT_RESET_REFUSED), 1);
        }
        let _ = t;
    }
}

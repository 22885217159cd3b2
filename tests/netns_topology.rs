//! The real topology with TLS on: `node sim --realtime` on the sim host (scripted forces on
//! both grippers, IRL-1's CAN bus tunnelled over Zenoh), `node arm` + `node guide` on the
//! torso host, `node base` on the base host, a CN=monitor watcher on the monitor host — every
//! process with the deployed secured Zenoh config and a throwaway PKI. The robot walks
//! straight; then each fault stops the wheels:
//!
//! - SIGSTOP / SIGKILL of the guide, SIGKILL of the arm, the torso's link cut: zero wheel
//!   speed within 200 ms of the last command the base host heard (the base's watchdog
//!   guarantee; the time from the signal is printed too: the guide goes silent `stale_ms`
//!   after its inputs stop, and silence — not an explicit zero command, which the base would
//!   obey through its 0.8 m/s² acceleration limit — is what engages the watchdog's ramp);
//! - a wheel module falling silent or going bus-off (scenario faults): the base reports it
//!   (`can.device_silent`, `base.wheel_faults`, a warning) and stops every wheel, latched:
//!   an authorised teleop operator's 0.3 m/s commands are ignored (counted).
//!
//! The tests take the topology one at a time (each runs five processes; together they would
//! starve each other on a two-core machine). Needs root and iproute2; skipped otherwise (a
//! failure if `CI` is set).

#![allow(clippy::unwrap_used)]

mod netns;

use std::sync::Mutex;
use std::time::Duration;

use netns::*;

const BOUND_MS: f64 = 200.0;
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// `HG_NETNS_STACK=0` skips these five-process tests (documented in deploy/netns/README.md:
/// on a machine starved by other work the arm → guide chain cannot keep up).
fn stack_disabled(test: &str) -> bool {
    let off = std::env::var("HG_NETNS_STACK").is_ok_and(|v| v == "0");
    if off {
        eprintln!("SKIPPED networked stack test `{test}`: HG_NETNS_STACK=0");
    }
    off
}

fn walk() -> String {
    "deploy/netns/scenarios/walk.toml".into()
}

/// The walk with `fault` (a `[[faults]]` table body) appended, written to the test's dir.
fn walk_with(net: &Net, fault: &str) -> String {
    let base =
        std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(walk()))
            .unwrap();
    let path = net.dir().join("scenario.toml");
    std::fs::write(&path, format!("{base}\n[[faults]]\n{fault}\n")).unwrap();
    path.to_str().unwrap().to_owned()
}

fn guide_cmds_after(watch: &Proc, t: u64) -> usize {
    cmds(watch)
        .iter()
        .filter(|c| c.t_ns > t && c.x_mps > 0.02)
        .count()
}

/// Whether the latest base state commands the wheels (guide commands obeyed).
fn walking_now(watch: &Proc) -> bool {
    states(watch).last().is_some_and(|s| s.speed > 0.05)
}

/// Waits until the base moves and, after a while, still does.
fn walking(r: &Robot) {
    wait_until(
        "the robot walking (guide commands obeyed)",
        Duration::from_secs(90),
        || walking_now(&r.watch),
    );
    std::thread::sleep(Duration::from_millis(1500));
    wait_until("the robot walking again", Duration::from_secs(30), || {
        walking_now(&r.watch)
    });
}

/// The base's watchdog: a command stops being live this long after it was stamped or heard.
const WATCHDOG_MS: f64 = 100.0;

/// The stop after a fault at `t_fault` (checked a while after it), from the base's own
/// states: `t_live` is the last state in which the base still obeyed a live command (so its
/// last command came at or after `t_live − watchdog`), `t_zero` the first zero-speed state
/// after it. Then `zero − last command ≤ (t_zero − t_live) + watchdog`, and that upper bound
/// must be within 200 ms. `t_live` is taken as the last one up to now, not up to the fault:
/// a fault injected by a command (`ip link set ... down`) takes effect some time after
/// `t_fault` on a loaded machine, and commands heard until then are still valid. (Under CPU
/// load the monitor may miss relayed commands, so the commands it heard are printed but not
/// used for the bound; a missed state only makes the bound larger.) Returns `t_zero`.
fn check_stop(what: &str, watch: &Proc, t_fault: u64) -> u64 {
    let st = states(watch);
    let live = st
        .iter()
        .filter(|s| s.active.is_some())
        .map(|s| s.t_ns)
        .max()
        .unwrap_or_else(|| panic!("{what}: no live command ever"));
    let zero = st
        .iter()
        .find(|s| s.t_ns > live && s.speed == 0.0)
        .unwrap_or_else(|| panic!("{what}: the base did not stop"))
        .t_ns;
    let heard = cmds(watch)
        .iter()
        .filter(|c| c.t_ns < zero)
        .map(|c| c.t_ns)
        .max()
        .unwrap_or(0);
    let ms = |t: u64| (t as f64 - t_fault as f64) / 1e6;
    let bound = (zero - live) as f64 / 1e6 + WATCHDOG_MS;
    println!(
        "{what}: last live state {:+.1} ms, first zero-speed state {:+.1} ms after the fault \
         → zero speed at most {bound:.1} ms after the base's last command (bound {BOUND_MS} \
         ms); last command the monitor heard {:+.1} ms",
        ms(live),
        ms(zero),
        ms(heard)
    );
    assert!(
        live + 200 * MS > t_fault,
        "{what}: the base was not obeying commands when the fault came (last live state \
         {:+.1} ms)",
        ms(live)
    );
    assert!(bound <= BOUND_MS, "{what}: {bound:.1} ms");
    zero
}

/// Waits until the base obeys the guide right now (the instant to inject a fault).
fn moving_now(r: &Robot, what: &str) {
    wait_until(what, Duration::from_secs(60), || {
        states(&r.watch)
            .last()
            .is_some_and(|s| s.speed > 0.02 && s.active.is_some())
    });
}

#[test]
fn the_real_stack_walks_straight_and_stops_when_the_guide_or_arm_fails() {
    if stack_disabled("walk") {
        return;
    }
    let _one = serial();
    let Some(net) = Net::up("walk") else { return };
    let mut r = net.robot(&walk());
    walking(&r);
    let st = states(&r.watch);
    let first = st.iter().find(|s| s.speed > 0.02).unwrap().clone();
    std::thread::sleep(Duration::from_millis(6000));
    let last = states(&r.watch).last().unwrap().clone();
    let dx = last.x_m - first.x_m;
    let secs = (last.t_ns - first.t_ns) as f64 / 1e9;
    println!(
        "walk: base odometry x {:.3} → {:.3} m in {secs:.1} s ({:.3} m/s), yaw {:+.4} rad, \
         wheel speed command {:.3} m/s, {} guide commands heard",
        first.x_m,
        last.x_m,
        dx / secs,
        last.yaw_rad,
        last.speed,
        cmds(&r.watch).len()
    );
    // Forward and straight; how far depends on how much CPU the five processes get (the
    // guide is silent whenever its joint states are late, and the base stops then).
    assert!(dx > 0.05, "x advanced {dx:.3} m");
    assert!(last.yaw_rad.abs() < 0.1, "yaw {}", last.yaw_rad);

    // 1. Freeze the guide.
    moving_now(&r, "moving before SIGSTOP");
    let t = now_ns();
    r.guide.signal("STOP");
    std::thread::sleep(Duration::from_millis(700));
    let zero = check_stop("guide SIGSTOPped", &r.watch, t);
    let t_cont = now_ns();
    assert_stopped_between(&r.watch, zero, t_cont, "guide frozen");
    r.guide.signal("CONT");
    wait_until("walking after SIGCONT", Duration::from_secs(20), || {
        states(&r.watch)
            .iter()
            .any(|s| s.t_ns > t_cont && s.speed > 0.02)
    });
    std::thread::sleep(Duration::from_millis(1000));

    // 2. Kill the arm: the guide's joint states go stale, the guide goes silent.
    moving_now(&r, "moving before the arm's SIGKILL");
    let t = now_ns();
    r.arm.signal("KILL");
    std::thread::sleep(Duration::from_millis(700));
    assert!(r.arm.wait_exit(Duration::from_secs(2)));
    let zero = check_stop("arm SIGKILLed", &r.watch, t);
    assert_stopped_between(&r.watch, zero, now_ns(), "arm dead");

    // The simulator's truth agrees with the odometry: forward, straight.
    r.sim.signal("INT");
    assert!(r.sim.wait_exit(Duration::from_secs(10)), "sim did not exit");
    let summary = net.summary().expect("sim summary");
    let pose = &summary["final_pose"];
    println!(
        "sim truth at the end: {pose}, path {} m",
        summary["path_length_m"]
    );
    assert!(pose["x_m"].as_f64().unwrap() > 0.05);
    assert!(pose["yaw_rad"].as_f64().unwrap().abs() < 0.1);
    assert!(pose["y_m"].as_f64().unwrap().abs() < 0.1);
}

#[test]
fn a_cut_torso_link_or_a_killed_guide_stops_the_real_stack() {
    if stack_disabled("tcut") {
        return;
    }
    let _one = serial();
    let Some(net) = Net::up("tcut") else { return };
    let mut r = net.robot(&walk());
    walking(&r);

    // 1. Cut the torso's link (it carries the torso's CAN tunnel too).
    moving_now(&r, "moving before the cut");
    let t_cut = now_ns();
    net.cut("torso");
    std::thread::sleep(Duration::from_millis(1500));
    let zero = check_stop("torso link cut", &r.watch, t_cut);
    let t_restore = now_ns();
    assert_stopped_between(&r.watch, zero, t_restore, "torso link down");
    net.restore("torso");
    wait_until("walking after the restore", Duration::from_secs(30), || {
        states(&r.watch)
            .iter()
            .any(|s| s.t_ns > t_restore && s.speed > 0.02)
    });
    let motion = states(&r.watch)
        .into_iter()
        .find(|s| s.t_ns > t_restore && s.speed > 0.0)
        .unwrap();
    let first_fresh = cmds(&r.watch)
        .into_iter()
        .find(|c| c.t_ns > t_restore && c.age_ms() <= 100.0)
        .unwrap();
    println!(
        "torso link restored: first fresh guide command +{:.0} ms, motion +{:.0} ms",
        (first_fresh.t_ns - t_restore) as f64 / 1e6,
        (motion.t_ns - t_restore) as f64 / 1e6
    );
    assert!(motion.t_ns + 5 * MS >= first_fresh.t_ns);
    std::thread::sleep(Duration::from_millis(1500));

    // 2. Kill the guide.
    moving_now(&r, "moving before the guide's SIGKILL");
    let t = now_ns();
    r.guide.signal("KILL");
    std::thread::sleep(Duration::from_millis(700));
    assert!(r.guide.wait_exit(Duration::from_secs(2)));
    let zero = check_stop("guide SIGKILLed", &r.watch, t);
    assert_stopped_between(&r.watch, zero, now_ns(), "guide dead");
}

/// A wheel fault in the scenario at 9 s: the base reports it and stops, and stays stopped
/// while an authorised teleop operator commands 0.3 m/s.
fn wheel_fault_stops_the_base(tag: &str, fault: &str, what: &str, log: &str) {
    if stack_disabled(tag) {
        return;
    }
    let _one = serial();
    let Some(net) = Net::up(tag) else { return };
    let scenario = walk_with(&net, fault);
    let r = net.robot(&scenario);
    // Walking before the fault is the scenario's intent, but how much depends on the CPU
    // the arm → guide chain gets; what is asserted is the fault's handling.
    wait_until("the wheel fault reported", Duration::from_secs(90), || {
        latest_diag(&r.watch).is_some_and(|d| counter(&d, "base.wheel_faults") >= 1)
    });
    let t_report = r
        .watch
        .lines()
        .iter()
        .find(|v| {
            v["kind"] == "diag" && v["counters"]["base.wheel_faults"].as_u64().unwrap_or(0) >= 1
        })
        .map(|v| v["t_ns"].as_u64().unwrap())
        .unwrap();
    // An authorised operator now commands from the teleop host (CN=teleop, the highest
    // priority source): the latch holds against it too.
    let mut teleop = net.spawn(
        "teleop",
        "teleop",
        &[
            "tool",
            "pub-cmd-vel",
            "--zenoh-config",
            SECURE_TELEOP,
            "--source",
            "teleop",
            "--rate-hz",
            "50",
            "--x-mps",
            "0.3",
            "--duration-s",
            "1.5",
            "--log-sends",
        ],
    );
    assert!(
        teleop.wait_exit(Duration::from_secs(20)),
        "teleop did not finish"
    );
    std::thread::sleep(Duration::from_millis(300));
    let t_end = now_ns();
    let st = states(&r.watch);
    let walked_before = st
        .iter()
        .filter(|s| s.t_ns < t_report && s.speed > 0.02)
        .count();
    let last_move = st
        .iter()
        .filter(|s| s.speed > 0.0)
        .map(|s| s.t_ns)
        .max()
        .unwrap_or(0);
    let first_zero = st
        .iter()
        .find(|s| s.t_ns > last_move && s.speed == 0.0)
        .unwrap()
        .t_ns;
    let d = latest_diag(&r.watch).unwrap();
    let commanded = guide_cmds_after(&r.watch, first_zero);
    let teleop_heard = cmds(&r.watch)
        .iter()
        .filter(|c| c.t_ns > first_zero && c.x_mps > 0.2)
        .count();
    println!("{what}: {walked_before} states with the wheels driven before the report");
    println!(
        "{what}: zero speed on every wheel {:+.0} ms from the fault report (diagnostics every \
         100 ms), stopped for the {:.0} ms after it while {commanded} commands (guide, then teleop: \
         {teleop_heard} heard at 0.3 m/s) arrived; \
         can.device_silent {}, can.bus_off {}, base.wheel_faults {}, ignored commands {}",
        (first_zero as f64 - t_report as f64) / 1e6,
        (t_end - first_zero) as f64 / 1e6,
        counter(&d, "can.device_silent"),
        counter(&d, "can.bus_off"),
        counter(&d, "base.wheel_faults"),
        counter(&d, "cmd_vel.ignored_wheel_fault"),
    );
    assert!(
        first_zero <= t_report + 100 * MS,
        "stopped only after the report"
    );
    assert_stopped_between(&r.watch, first_zero, t_end, what);
    assert_eq!(counter(&d, "base.wheel_faults"), 1);
    assert_eq!(counter(&d, "can.device_silent"), 1);
    assert!(counter(&d, "cmd_vel.ignored_wheel_fault") > 0);
    assert!(teleop_heard >= 20, "teleop commands heard: {teleop_heard}");
    assert!(counter(&d, "cmd_vel.ignored_wheel_fault") >= 20);
    let err = net.log("base");
    assert!(err.contains(log), "no warning `{log}` in the base's log");
}

#[test]
fn a_silent_wheel_module_is_reported_and_stops_the_base() {
    wheel_fault_stops_the_base(
        "wsil",
        "kind = \"device_silent\"\ncan_node = 10\nat_s = 9.0",
        "wheel module 10 silent",
        "wheel module silent",
    );
}

#[test]
fn a_wheel_module_gone_bus_off_is_reported_and_stops_the_base() {
    wheel_fault_stops_the_base(
        "wbof",
        "kind = \"device_bus_off\"\ncan_node = 11\nat_s = 9.0",
        "wheel module 11 bus-off",
        "wheel module silent",
    );
}

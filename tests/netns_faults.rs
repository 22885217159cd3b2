//! The base node and a commander on separate hosts (network namespaces joined by veths
//! through a bridge, `deploy/netns/topology.sh`), Zenoh over TLS between them (the deployed
//! secured configs, a throwaway PKI, CN=torso commander, CN=monitor watcher): the
//! robot moves, and every fault — link cut, commander SIGKILLed, commander frozen — stops
//! the wheels within 200 ms of the last command heard (relayed by the base); nothing but fresh
//! commands moves it again.
//!
//! Times are measured by `handguide tool watch` on the monitor host (a TLS client of the base
//! node): receive times of the commands and of the base states, on one clock.
//! Needs root and iproute2; skipped otherwise (a failure if `CI` is set).

#![allow(clippy::unwrap_used)]

mod netns;

use std::time::Duration;

use netns::*;

const BOUND_MS: f64 = 200.0;
/// The watcher hears a command relayed by the base and the base's reaction in either order:
/// "not before the first fresh command" allows this much of a reordering.
const SAME_MS: u64 = 5;

fn print_stop(what: &str, s: &Stop, t_fault: u64) {
    println!(
        "{what}: last command heard {:+.1} ms, last nonzero state {:+.1} ms, first zero-speed \
         state {:+.1} ms after the fault → stop {:.1} ms after the last command (bound {BOUND_MS} ms)",
        (s.last_cmd_ns as f64 - t_fault as f64) / 1e6,
        (s.last_nonzero_ns as f64 - t_fault as f64) / 1e6,
        (s.first_zero_ns as f64 - t_fault as f64) / 1e6,
        s.latency_ms()
    );
}

fn moving_start(net: &Net) -> (Proc, Proc, Proc) {
    let (base, watch) = net.base_and_watcher();
    let cmdr = net.commander("cmd1", 0.3, &[]);
    wait_until("the base moving", Duration::from_secs(10), || {
        moving(&watch)
    });
    // Steady state.
    std::thread::sleep(Duration::from_millis(800));
    (base, watch, cmdr)
}

fn first_motion_after(watch: &Proc, t: u64) -> Option<State> {
    states(watch)
        .into_iter()
        .find(|s| s.t_ns > t && s.speed > 0.0)
}

#[test]
fn a_commander_on_the_torso_moves_the_base() {
    let Some(net) = Net::up("move") else { return };
    let (_base, watch) = net.base_and_watcher();
    let t0 = now_ns();
    let _cmdr = net.commander("cmd1", 0.3, &[]);
    wait_until("the base moving", Duration::from_secs(10), || {
        moving(&watch)
    });
    std::thread::sleep(Duration::from_millis(500));
    let first = first_motion_after(&watch, t0).unwrap();
    let c = cmds(&watch);
    let ages: Vec<f64> = c.iter().map(Cmd::age_ms).collect();
    let max_age = ages.iter().copied().fold(0.0, f64::max);
    let top = states(&watch).last().unwrap().speed;
    println!(
        "torso → base over TLS: first wheel command {:.0} ms after the commander started, \
         {} commands heard, max transit {max_age:.2} ms, wheel speed command {top:.3} m/s",
        (first.t_ns - t0) as f64 / 1e6,
        c.len()
    );
    assert!(top > 0.25, "wheel speed command {top}");
    assert!(max_age < 50.0);
}

#[test]
fn a_cut_link_stops_the_base_and_only_fresh_commands_move_it_again() {
    let Some(net) = Net::up("cut") else { return };
    let (_base, watch, mut cmdr) = moving_start(&net);

    // 1. Cut the torso's link while moving; the commander keeps publishing into it.
    let t_cut = now_ns();
    net.cut("torso");
    std::thread::sleep(Duration::from_millis(600));
    let s = measure_stop(&watch, t_cut).expect("the base did not stop after the link cut");
    print_stop("link cut", &s, t_cut);
    assert!(s.latency_ms() <= BOUND_MS);
    std::thread::sleep(Duration::from_millis(900));
    let t_restore = now_ns();
    assert_stopped_between(&watch, s.first_zero_ns, t_restore, "link down");

    // 2. Restore: queued commands (now stale) arrive first and must not move it; the live
    // commander's fresh ones do.
    net.restore("torso");
    wait_until("moving after restore", Duration::from_secs(15), || {
        first_motion_after(&watch, t_restore).is_some()
    });
    let motion = first_motion_after(&watch, t_restore).unwrap();
    let after: Vec<Cmd> = cmds(&watch)
        .into_iter()
        .filter(|c| c.t_ns > t_restore)
        .collect();
    let stale = after.iter().filter(|c| c.age_ms() > 100.0).count();
    let first_fresh = after.iter().find(|c| c.age_ms() <= 100.0).unwrap();
    println!(
        "link restored: {stale} stale queued commands delivered (oldest {:.0} ms), first fresh \
         command +{:.0} ms, motion again +{:.0} ms after the restore",
        after.iter().map(Cmd::age_ms).fold(0.0, f64::max),
        (first_fresh.t_ns - t_restore) as f64 / 1e6,
        (motion.t_ns - t_restore) as f64 / 1e6
    );
    assert!(
        motion.t_ns + SAME_MS * MS >= first_fresh.t_ns,
        "moved before any fresh command arrived"
    );

    // 3. Cut again, kill the commander behind the cut, restore: nothing moves (whatever the
    // dead commander's socket still delivers is stale) until a new commander starts.
    std::thread::sleep(Duration::from_millis(500));
    let t_cut2 = now_ns();
    net.cut("torso");
    std::thread::sleep(Duration::from_millis(400));
    let s2 = measure_stop(&watch, t_cut2).expect("no stop after the second cut");
    print_stop("second link cut", &s2, t_cut2);
    assert!(s2.latency_ms() <= BOUND_MS);
    cmdr.signal("KILL");
    assert!(cmdr.wait_exit(Duration::from_secs(2)));
    let t_restore2 = now_ns();
    net.restore("torso");
    std::thread::sleep(Duration::from_millis(1500));
    let t_new = now_ns();
    assert_stopped_between(
        &watch,
        s2.first_zero_ns,
        t_new,
        "restored without a commander",
    );
    let late: Vec<Cmd> = cmds(&watch)
        .into_iter()
        .filter(|c| c.t_ns > t_restore2)
        .collect();
    println!(
        "restored with the commander dead: {} late commands delivered, none moved the base",
        late.len()
    );
    assert!(late.iter().all(|c| c.age_ms() > 100.0));
    let _cmdr2 = net.commander("cmd2", 0.3, &[]);
    wait_until(
        "moving with a new commander",
        Duration::from_secs(10),
        || first_motion_after(&watch, t_new).is_some(),
    );
    let m2 = first_motion_after(&watch, t_new).unwrap();
    let fresh2 = cmds(&watch)
        .into_iter()
        .find(|c| c.t_ns > t_new && c.stamp_ns >= t_new)
        .unwrap();
    println!(
        "new commander: first command +{:.0} ms, motion +{:.0} ms after its start",
        (fresh2.t_ns - t_new) as f64 / 1e6,
        (m2.t_ns - t_new) as f64 / 1e6
    );
    assert!(m2.t_ns + SAME_MS * MS >= fresh2.t_ns);
}

#[test]
fn a_killed_commander_stops_the_base() {
    let Some(net) = Net::up("kill") else { return };
    let (_base, watch, mut cmdr) = moving_start(&net);
    let t_kill = now_ns();
    cmdr.signal("KILL");
    std::thread::sleep(Duration::from_millis(600));
    assert!(cmdr.wait_exit(Duration::from_secs(1)));
    let s = measure_stop(&watch, t_kill).expect("the base did not stop after SIGKILL");
    print_stop("commander SIGKILLed", &s, t_kill);
    assert!(s.latency_ms() <= BOUND_MS);
    assert_stopped_between(&watch, s.first_zero_ns, now_ns(), "commander dead");
}

#[test]
fn a_frozen_commander_stops_the_base_and_its_backlog_is_not_obeyed() {
    let Some(net) = Net::up("stop") else { return };
    let (_base, watch, cmdr) = moving_start(&net);
    let stale_before = counter(&latest_diag(&watch).unwrap(), "rx.stale");
    let t_stop = now_ns();
    cmdr.signal("STOP");
    std::thread::sleep(Duration::from_millis(1000));
    let s = measure_stop(&watch, t_stop).expect("the base did not stop after SIGSTOP");
    print_stop("commander SIGSTOPped", &s, t_stop);
    assert!(s.latency_ms() <= BOUND_MS);
    let t_cont = now_ns();
    assert_stopped_between(&watch, s.first_zero_ns, t_cont, "commander frozen");

    // SIGCONT: anything it had stamped before the freeze is stale; it moves again only on
    // commands stamped after it woke up.
    cmdr.signal("CONT");
    wait_until("moving after SIGCONT", Duration::from_secs(5), || {
        first_motion_after(&watch, t_cont).is_some()
    });
    let motion = first_motion_after(&watch, t_cont).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let after: Vec<Cmd> = cmds(&watch)
        .into_iter()
        .filter(|c| c.t_ns > t_cont)
        .collect();
    let stale: Vec<&Cmd> = after.iter().filter(|c| c.age_ms() > 150.0).collect();
    let first_fresh = after.iter().find(|c| c.age_ms() <= 100.0).unwrap();
    let stale_counted = counter(&latest_diag(&watch).unwrap(), "rx.stale") - stale_before;
    let burst = after.iter().filter(|c| c.t_ns < t_cont + 50 * MS).count();
    println!(
        "SIGCONT: {} stale (pre-freeze) commands delivered, base counted {stale_counted} \
         rx.stale; {burst} commands in the first 50 ms (catch-up burst, stamped fresh); first \
         fresh command +{:.1} ms, motion +{:.1} ms after SIGCONT",
        stale.len(),
        (first_fresh.t_ns - t_cont) as f64 / 1e6,
        (motion.t_ns - t_cont) as f64 / 1e6
    );
    assert!(stale_counted >= stale.len() as u64);
    assert!(
        motion.t_ns + SAME_MS * MS >= first_fresh.t_ns,
        "moved before a fresh command arrived"
    );
}

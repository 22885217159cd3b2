//! The soak: the real stack on its network-namespace hosts (TLS and access control on, as in
//! tests/netns_topology.rs), the simulated person walking the robot (8 N forward on each
//! gripper) while faults are injected one slot at a time in a seeded order, and every fault
//! checked:
//!
//! | fault | what is checked |
//! |---|---|
//! | torso link cut, then restored | zero speed ≤ 200 ms after the base's last command; stopped while cut; motion again only after a fresh command |
//! | SIGKILL of the guide / the arm, then a restart | zero speed ≤ 200 ms after the last command; walking again after the restart |
//! | SIGSTOP of the guide / the arm, then SIGCONT | the same, and the frozen node's backlog is not obeyed (motion again only after a fresh command) |
//! | SIGKILL of the base, then a restart | every wheel module stops ≤ 200 ms after the kill (their own command timeout, seen in the simulator's log); the new base moves only while obeying a live command (its states say which), and walks again |
//! | SIGSTOP of the base, then SIGCONT | every wheel module stops ≤ 200 ms after the freeze; the backlog it finds on waking is refused as stale (`rx.stale` grows), and it walks again (on a fresh command; frozen past the lease, its links closed, on a live command its states name) |
//! | a wheel module silent / bus-off for 2 s (scenario faults, timed from the simulator's `scenario fault began` line: realtime pacing slips behind wall time under load) | reported (`base.wheel_faults`, counted by the running incarnation) within 10 s of it, zero speed ≤ 100 ms after the report, latched until an operator's e-stop reset (teleop host), then walking again |
//! | junk bursts on `cmd_vel/teleop`, `cmd_vel/guide`, `estop`, `torso/arm/left/joint_state` and the base's CAN tunnel key, each from the identity allowed to publish there | every payload refused and counted by its receiver, exactly (the sum of its `rx.*` refusal counters grows by the burst's size) |
//!
//! and over the whole run: no node process exits unless killed by the soak, none logs a
//! panic, and the resident memory of each process grows by at most 20 % + 8 MiB between its
//! first and its last sample.
//!
//! `HG_SOAK_S` (default 0: the short mode, each fault once, about 4 minutes) sets a duration:
//! slots of random faults until it has passed. `HG_SOAK_SEED` (default 1) seeds the order and
//! the hold times. `HG_SOAK_REPORT=FILE` writes the per-fault report as JSON lines. The long
//! run's report is in docs/RELIABILITY.md. Needs root and iproute2 (skipped otherwise, a
//! failure with `CI` set); `HG_NETNS_STACK=0` skips it like the other five-process tests.

#![allow(clippy::unwrap_used)]

mod netns;

use std::collections::{BTreeMap, HashMap};
use std::time::{Duration, Instant};

use netns::*;
use serde_json::{Value, json};

const BOUND_MS: f64 = 200.0;
/// The base's watchdog (docs/NODES.md): a command stops being live this long after it was
/// stamped or heard.
const WATCHDOG_MS: f64 = 100.0;
/// The nominal length of one fault's slot.
const SLOT: Duration = Duration::from_secs(16);
/// A junk burst's size.
const JUNK: u64 = 40;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Fault {
    CutTorso,
    KillGuide,
    StopGuide,
    KillArm,
    StopArm,
    KillBase,
    StopBase,
    WheelSilent,
    WheelBusOff,
    Junk,
}

const ALL: [Fault; 10] = [
    Fault::CutTorso,
    Fault::KillGuide,
    Fault::StopGuide,
    Fault::KillArm,
    Fault::StopArm,
    Fault::KillBase,
    Fault::StopBase,
    Fault::WheelSilent,
    Fault::WheelBusOff,
    Fault::Junk,
];

fn xorshift(s: &mut u64) -> u64 {
    *s ^= *s << 13;
    *s ^= *s >> 7;
    *s ^= *s << 17;
    *s
}

/// `[lo, hi)` ms, seeded.
/// When every simulated wheel module had stopped following the hosts after `t_ns` (wall
/// clock), from the simulator's log (`simulated device stopped following the hosts`,
/// `device=wheel_…`, `wall_unix_ns=…`); `None` if one of the four did not.
fn wheels_stopped_after(sim_log: &str, t_ns: u64) -> Option<u64> {
    let mut first: BTreeMap<String, u64> = BTreeMap::new();
    for line in sim_log.lines() {
        let line = strip_ansi(line);
        if !line.contains("simulated device stopped following the hosts") {
            continue;
        }
        let (Some(device), Some(at)) = (
            log_field(&line, "device"),
            log_field(&line, "wall_unix_ns").and_then(|v| v.parse::<u64>().ok()),
        ) else {
            continue;
        };
        if device.starts_with("wheel_") && at > t_ns {
            first.entry(device).or_insert(at);
        }
    }
    (first.len() == 4)
        .then(|| first.values().copied().max())
        .flatten()
}

/// When (wall clock, ns) the simulator's log says a scenario fault began on CAN node
/// `node`, the first such line after `t_ns` (`scenario fault began … can_node=… wall_unix_ns=…`).
/// The simulator slips behind wall time on a loaded host, so the fault's scheduled time
/// is not when it reached the bus.
fn fault_began_after(sim_log: &str, node: u8, t_ns: u64) -> Option<u64> {
    fault_line_after(sim_log, "scenario fault began", node, t_ns)
}

/// The same for the line saying it ended (`scenario fault ended`).
fn fault_ended_after(sim_log: &str, node: u8, t_ns: u64) -> Option<u64> {
    fault_line_after(sim_log, "scenario fault ended", node, t_ns)
}

fn fault_line_after(sim_log: &str, message: &str, node: u8, t_ns: u64) -> Option<u64> {
    sim_log
        .lines()
        .map(strip_ansi)
        .filter(|l| l.contains(message))
        .filter(|l| log_field(l, "can_node").is_some_and(|n| n == node.to_string()))
        .filter_map(|l| log_field(&l, "wall_unix_ns")?.parse::<u64>().ok())
        .find(|&at| at > t_ns)
}

/// The wall clock (ns since the Unix epoch, as [`now_ns`]) at `at`.
fn wall_ns(at: Instant) -> u64 {
    let now = Instant::now();
    let (past, future) = (
        now.saturating_duration_since(at),
        at.saturating_duration_since(now),
    );
    now_ns() - past.as_nanos() as u64 + future.as_nanos() as u64
}

/// The value of `name=value` in a tracing log line, quotes trimmed.
fn log_field(line: &str, name: &str) -> Option<String> {
    let key = format!(" {name}=");
    let rest = &line[line.find(&key)? + key.len()..];
    Some(rest.split_whitespace().next()?.trim_matches('"').to_owned())
}

/// A log line without its terminal colour codes.
fn strip_ansi(line: &str) -> String {
    let mut out = String::with_capacity(line.len());
    let mut chars = line.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for c in chars.by_ref() {
                if c.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// The Zenoh lease of the secured configs (deploy/zenoh/secure/*.json5): a peer silent
/// this long has its links closed.
const LEASE: Duration = Duration::from_millis(500);

fn hold(rng: &mut u64, lo: u64, hi: u64) -> Duration {
    Duration::from_millis(lo + xorshift(rng) % (hi - lo))
}

/// The watcher's lines, parsed and kept (the watcher's own buffer is emptied at each pull).
#[derive(Default)]
struct Tape {
    states: Vec<State>,
    cmds: Vec<Cmd>,
    /// The latest counters of each node's diagnostics, with when they were heard.
    diag: HashMap<String, (u64, serde_json::Map<String, Value>)>,
}

impl Tape {
    fn pull(&mut self, watch: &Proc) {
        let lines = watch.take_lines();
        self.states.extend(parse_states(&lines));
        self.cmds.extend(parse_cmds(&lines));
        for v in lines.iter().filter(|v| v["kind"] == "diag") {
            if let (Some(n), Some(t), Some(c)) = (
                v["node"].as_str(),
                v["t_ns"].as_u64(),
                v["counters"].as_object(),
            ) {
                self.diag.insert(n.to_owned(), (t, c.clone()));
            }
        }
    }

    fn counter(&self, node: &str, name: &str) -> u64 {
        self.diag.get(node).map_or(0, |(_, c)| counter(c, name))
    }

    /// The sum of `node`'s refusal counters (`rx.malformed`, `rx.oversize`,
    /// `rx.unknown_schema`, `rx.invalid`, also behind a prefix such as `can.tunnel.`).
    fn refused(&self, node: &str) -> u64 {
        self.diag.get(node).map_or(0, |(_, c)| {
            c.iter()
                .filter(|(k, _)| {
                    [
                        "rx.malformed",
                        "rx.oversize",
                        "rx.unknown_schema",
                        "rx.invalid",
                    ]
                    .iter()
                    .any(|r| k.ends_with(r))
                })
                .filter_map(|(_, v)| v.as_u64())
                .sum()
        })
    }

    fn diag_time(&self, node: &str) -> u64 {
        self.diag.get(node).map_or(0, |(t, _)| *t)
    }

    fn walking(&self) -> bool {
        self.states
            .last()
            .is_some_and(|s| s.speed > 0.05 && s.active.as_deref() == Some("guide"))
    }
}

/// The running stack, its watcher and what it heard.
struct Soak<'n> {
    net: &'n Net,
    base: Proc,
    arm: Proc,
    guide: Proc,
    sim: Proc,
    watch: Proc,
    tape: Tape,
    /// Restarts per process name (for unique log names).
    restarts: HashMap<&'static str, u32>,
    /// First and latest resident memory of each process incarnation, KiB.
    rss: HashMap<String, (u64, u64)>,
    report: Vec<Value>,
    failures: Vec<String>,
    /// The invariant "moving only on a live command" holds for every state up to here.
    invariant_checked_to: u64,
    states_checked: usize,
}

impl Soak<'_> {
    fn pull(&mut self) {
        self.tape.pull(&self.watch);
    }

    fn sleep(&mut self, d: Duration) {
        let end = Instant::now() + d;
        while Instant::now() < end {
            std::thread::sleep(Duration::from_millis(50).min(end - Instant::now()));
            self.pull();
        }
    }

    /// Waits until `f` holds (pulling the tape); whether it did within `timeout`.
    fn wait(&mut self, timeout: Duration, mut f: impl FnMut(&Tape) -> bool) -> bool {
        let end = Instant::now() + timeout;
        loop {
            self.pull();
            if f(&self.tape) {
                return true;
            }
            if Instant::now() >= end {
                return false;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn fail(&mut self, what: String) {
        eprintln!("SOAK FAILURE: {what}");
        self.failures.push(what);
    }

    fn sample_rss(&mut self) {
        for (name, p) in [
            ("base", &self.base),
            ("arm", &self.arm),
            ("guide", &self.guide),
            ("sim", &self.sim),
        ] {
            if let Some(kib) = p.rss_kib() {
                let key = format!("{name}#{}", self.restarts.get(name).copied().unwrap_or(0));
                self.rss
                    .entry(key)
                    .and_modify(|e| e.1 = kib)
                    .or_insert((kib, kib));
            }
        }
    }

    /// The stop after a command-removing fault at `t_fault`, from the base's own states (as
    /// tests/netns_topology.rs `check_stop`): `live` = the last state obeying a live command,
    /// `zero` = the first zero-speed state after it; zero speed came at most
    /// `(zero − live) + watchdog` after the base's last valid command.
    fn stop_after(&mut self, what: &str, t_fault: u64) -> Option<u64> {
        let st = &self.tape.states;
        let Some(live) = st
            .iter()
            .filter(|s| s.active.is_some())
            .map(|s| s.t_ns)
            .max()
        else {
            self.fail(format!("{what}: no live command ever"));
            return None;
        };
        let Some(zero) = st
            .iter()
            .find(|s| s.t_ns > live && s.speed == 0.0)
            .map(|s| s.t_ns)
        else {
            self.fail(format!("{what}: the base did not stop"));
            return None;
        };
        let bound = (zero - live) as f64 / 1e6 + WATCHDOG_MS;
        let from_fault = (zero as f64 - t_fault as f64) / 1e6;
        self.report.push(json!({
            "fault": what, "stop_ms_after_last_command_at_most": bound,
            "zero_speed_ms_after_fault": from_fault,
        }));
        println!(
            "{what}: zero speed ≤ {bound:.1} ms after the base's last command ({from_fault:+.0} ms from the fault)"
        );
        if live + 200 * MS <= t_fault {
            self.fail(format!(
                "{what}: the base was not obeying commands at the fault"
            ));
        }
        if bound > BOUND_MS {
            self.fail(format!(
                "{what}: zero speed {bound:.1} ms after the last command"
            ));
        }
        Some(zero)
    }

    /// Stopped from `from` to `to` (states heard all along, every one at zero speed).
    fn stopped_between(&mut self, what: &str, from: u64, to: u64) {
        let st: Vec<State> = self
            .tape
            .states
            .iter()
            .filter(|s| s.t_ns >= from && s.t_ns <= to)
            .cloned()
            .collect();
        let span_ms = (to.saturating_sub(from)) / MS;
        if (st.len() as u64) < span_ms / 20 {
            self.fail(format!("{what}: only {} states in {span_ms} ms", st.len()));
        }
        if let Some(s) = st.iter().find(|s| s.speed != 0.0) {
            self.fail(format!(
                "{what}: the base moved while it should be stopped: {s:?}"
            ));
        }
    }

    /// After `t_from`, the first state with motion comes no earlier than the first fresh
    /// command the watcher heard (5 ms of slack for the two paths' timing), and comes
    /// within 30 s.
    fn moves_only_on_fresh(&mut self, what: &str, t_from: u64) {
        if !self.wait(Duration::from_secs(30), |t| {
            t.states.iter().any(|s| s.t_ns > t_from && s.speed > 0.02)
        }) {
            self.fail(format!("{what}: not walking again within 30 s"));
            return;
        }
        let motion = self
            .tape
            .states
            .iter()
            .find(|s| s.t_ns > t_from && s.speed > 0.0)
            .unwrap()
            .t_ns;
        let fresh = self
            .tape
            .cmds
            .iter()
            .find(|c| c.t_ns > t_from && c.age_ms() <= 100.0)
            .map(|c| c.t_ns);
        match fresh {
            Some(f) if motion + 5 * MS >= f => println!(
                "{what}: motion again {:+.0} ms after the recovery, first fresh command {:+.0} ms",
                (motion - t_from) as f64 / 1e6,
                (f - t_from) as f64 / 1e6
            ),
            _ => self.fail(format!("{what}: moved before any fresh command")),
        }
    }

    /// Walking again after `t_from`, where the watcher's own command stream cannot date the
    /// first fresh command: a base whose links were all closed (restarted, or frozen past the
    /// lease) drives on the guide's commands before the routes that relay them to the watcher
    /// are declared again (seen: the first relayed command heard after the first motion).
    /// The base's states say which live command each step obeyed; the first moving one must
    /// name one, and the run-wide check holds every moving state to that.
    fn walks_again_obeying_live_commands(&mut self, what: &str, t_from: u64) {
        if !self.wait(Duration::from_secs(30), |t| {
            t.states.iter().any(|s| s.t_ns > t_from && s.speed > 0.02)
        }) {
            self.fail(format!("{what}: not walking again within 30 s"));
            return;
        }
        let first = self
            .tape
            .states
            .iter()
            .find(|s| s.t_ns > t_from && s.speed > 0.0)
            .cloned();
        match first {
            Some(s) if s.active.is_some() => println!(
                "{what}: motion again {:+.0} ms after the recovery, obeying {:?}",
                (s.t_ns - t_from) as f64 / 1e6,
                s.active
            ),
            other => self.fail(format!("{what}: moved on no live command: {other:?}")),
        }
    }

    /// Nothing commands the wheels after `t` (the base killed or frozen): the modules' own
    /// command timeout must stop every one of them within 200 ms (the simulator logs each
    /// module that stops following the hosts).
    fn wheels_stop_by_themselves(&mut self, what: &str, t: u64) {
        match wheels_stopped_after(&self.net.log("sim"), t) {
            Some(stop_ns) => {
                let ms = (stop_ns - t) as f64 / 1e6;
                println!("{what}: every wheel module stopped {ms:.1} ms after");
                self.report
                    .push(json!({"fault": what, "wheels_stopped_ms": ms}));
                if ms > 200.0 {
                    self.fail(format!("{what}: wheels stopped only after {ms:.1} ms"));
                }
            }
            None => self.fail(format!("{what}: not every wheel module stopped")),
        }
    }

    fn restart(&mut self, which: &'static str) {
        let n = self.restarts.entry(which).or_insert(0);
        *n += 1;
        let name = format!("{which}-{n}");
        let p = match which {
            "guide" => self.net.spawn_guide(&name),
            "arm" => self.net.spawn_arm(&name),
            _ => self.net.spawn_base(&name),
        };
        let old = match which {
            "guide" => std::mem::replace(&mut self.guide, p),
            "arm" => std::mem::replace(&mut self.arm, p),
            _ => std::mem::replace(&mut self.base, p),
        };
        drop(old);
    }

    fn proc(&self, which: &str) -> &Proc {
        match which {
            "guide" => &self.guide,
            "arm" => &self.arm,
            _ => &self.base,
        }
    }

    fn walk_first(&mut self, what: &str) -> bool {
        if self.wait(Duration::from_secs(45), Tape::walking) {
            return true;
        }
        self.fail(format!(
            "{what}: the robot was not walking before the fault"
        ));
        false
    }

    fn run(&mut self, fault: Fault, rng: &mut u64, wheel_at: Option<(Instant, u8)>) {
        match fault {
            Fault::CutTorso => {
                if !self.walk_first("torso cut") {
                    return;
                }
                let t = now_ns();
                self.net.cut("torso");
                self.sleep(hold(rng, 700, 2500));
                let zero = self.stop_after("torso link cut", t);
                let t_restore = now_ns();
                if let Some(zero) = zero {
                    self.stopped_between("torso link down", zero, t_restore);
                }
                self.net.restore("torso");
                self.moves_only_on_fresh("torso link restored", t_restore);
            }
            Fault::KillGuide | Fault::KillArm | Fault::StopGuide | Fault::StopArm => {
                let which = if matches!(fault, Fault::KillGuide | Fault::StopGuide) {
                    "guide"
                } else {
                    "arm"
                };
                let kill = matches!(fault, Fault::KillGuide | Fault::KillArm);
                if !self.walk_first(which) {
                    return;
                }
                let t = now_ns();
                self.proc(which).signal(if kill { "KILL" } else { "STOP" });
                self.sleep(hold(rng, 500, if kill { 1500 } else { 2000 }));
                let what = format!("{which} {}", if kill { "SIGKILLed" } else { "SIGSTOPped" });
                if let Some(zero) = self.stop_after(&what, t) {
                    self.stopped_between(&what, zero, now_ns());
                }
                let t_back = now_ns();
                let back = if kill {
                    self.restart(which);
                    "restarted"
                } else {
                    self.proc(which).signal("CONT");
                    "SIGCONTinued"
                };
                self.moves_only_on_fresh(&format!("{which} {back}"), t_back);
            }
            Fault::KillBase => {
                if !self.walk_first("base") {
                    return;
                }
                let t = now_ns();
                self.base.signal("KILL");
                self.sleep(hold(rng, 300, 1500));
                self.wheels_stop_by_themselves("base SIGKILLed", t);
                let t_restart = now_ns();
                self.restart("base");
                // The new base drives only on live commands: its first state the watcher
                // hears (it reconnects to the new base) obeys one or is stopped.
                if !self.wait(Duration::from_secs(20), |t| {
                    t.states.iter().any(|s| s.t_ns > t_restart)
                }) {
                    self.fail("base restarted: no state within 20 s".into());
                    return;
                }
                let first = self
                    .tape
                    .states
                    .iter()
                    .find(|s| s.t_ns > t_restart)
                    .unwrap()
                    .clone();
                println!(
                    "base restarted: first state heard {:+.0} ms after the restart: {} m/s, {}, obeying {:?}",
                    (first.t_ns - t_restart) as f64 / 1e6,
                    first.speed,
                    first.mode,
                    first.active
                );
                if first.speed != 0.0 && first.active.is_none() {
                    self.fail(format!("base restarted moving on no command: {first:?}"));
                }
                self.walks_again_obeying_live_commands("base restarted", t_restart);
            }
            Fault::StopBase => {
                if !self.walk_first("base") {
                    return;
                }
                let stale0 = self.tape.counter("base", "rx.stale");
                let held = hold(rng, 500, 2000);
                let t = now_ns();
                self.base.signal("STOP");
                self.sleep(held);
                self.wheels_stop_by_themselves("base SIGSTOPped", t);
                let t_cont = now_ns();
                self.base.signal("CONT");
                // Whatever of the backlog reaches it on waking is refused as stale (a hold
                // past the 500 ms lease closes its links, and the backlog goes with them);
                // the base walks again on fresh commands without an operator.
                self.wait(Duration::from_secs(10), |t| {
                    t.diag_time("base") > t_cont + 200 * MS
                });
                let stale = self.tape.counter("base", "rx.stale").saturating_sub(stale0);
                let stalls = self.tape.counter("base", "base.own_stall");
                println!(
                    "base SIGCONTinued after {} ms: {stale} stale commands refused, \
                     base.own_stall {stalls}",
                    held.as_millis()
                );
                self.report.push(json!({
                    "fault": "base SIGSTOPped", "held_ms": held.as_millis() as u64,
                    "backlog_refused_stale": stale, "own_stall": stalls,
                }));
                if held >= LEASE {
                    // Its links were closed meanwhile, so the watcher's relayed commands come
                    // back late, as after a restart.
                    self.walks_again_obeying_live_commands("base SIGCONTinued", t_cont);
                } else {
                    self.moves_only_on_fresh("base SIGCONTinued", t_cont);
                }
            }
            Fault::WheelSilent | Fault::WheelBusOff => {
                let what = if fault == Fault::WheelSilent {
                    "wheel module silent"
                } else {
                    "wheel module bus-off"
                };
                let Some((at, node)) = wheel_at else {
                    self.fail(format!("{what}: not scheduled"));
                    return;
                };
                // The count to grow from is the running base's: after a restart the tape can
                // still hold the dead incarnation's last diagnostics (a count the new base
                // starts again from 0), so wait for diagnostics heard from now on.
                let t0 = now_ns();
                if !self.wait(Duration::from_secs(5), |t| t.diag_time("base") > t0) {
                    self.fail(format!("{what}: no diagnostics of the base"));
                    return;
                }
                let faults0 = self.tape.counter("base", "base.wheel_faults");
                // The fault is scheduled in simulated time; under realtime pacing the simulator
                // slips behind wall time on a loaded host, so it reaches the bus later than
                // planned: its own log says when (seen in CI: a fault ~10 s late, the report
                // waited for in the wrong window, the latch never reset).
                let at_ns = wall_ns(at);
                let slot_ns = at_ns - 8_000 * MS;
                if let Some(early) =
                    fault_began_after(&self.net.log("sim"), node, slot_ns).filter(|&b| b <= t0)
                {
                    self.fail(format!(
                        "{what} (node {node}): began {:.1} s before the check could take its \
                         baseline (the previous fault overran the slot)",
                        (t0 - early) as f64 / 1e9
                    ));
                    return;
                }
                let mut began = None;
                let wait = at.saturating_duration_since(Instant::now()) + Duration::from_secs(60);
                let net = self.net;
                self.wait(wait, |_| {
                    began = fault_began_after(&net.log("sim"), node, t0);
                    began.is_some()
                });
                let Some(t_fault) = began else {
                    self.fail(format!(
                        "{what} (node {node}): the simulator never applied it"
                    ));
                    return;
                };
                let late_ms = (t_fault as f64 - at_ns as f64) / 1e6;
                if !self.wait(Duration::from_secs(10), |t| {
                    t.counter("base", "base.wheel_faults") > faults0
                }) {
                    self.fail(format!(
                        "{what} (node {node}): on the bus {late_ms:+.0} ms from its plan, never \
                         reported within 10 s"
                    ));
                    return;
                }
                let t_report = self.tape.diag_time("base");
                self.sleep(Duration::from_millis(400));
                let zero = self
                    .tape
                    .states
                    .iter()
                    .rev()
                    .take_while(|s| s.speed == 0.0)
                    .last()
                    .map(|s| s.t_ns);
                match zero {
                    Some(z) if z <= t_report + 100 * MS => {
                        let ms = (z as f64 - t_report as f64) / 1e6;
                        println!("{what} (node {node}): zero speed {ms:+.0} ms from the report");
                        self.report
                            .push(json!({"fault": what, "zero_speed_ms_after_report": ms}));
                    }
                    _ => self.fail(format!("{what}: not stopped within 100 ms of the report")),
                }
                // The module comes back after 2 s (simulated); the latch holds until an
                // operator resets.
                let mut ended = None;
                self.wait(Duration::from_secs(30), |_| {
                    ended = fault_ended_after(&net.log("sim"), node, t_fault);
                    ended.is_some()
                });
                if ended.is_none() {
                    self.fail(format!(
                        "{what} (node {node}): the simulator never ended it"
                    ));
                }
                println!(
                    "{what} (node {node}): on the bus {late_ms:+.0} ms from its plan (the \
                     simulator's slip), for {:.0} ms",
                    ended.map_or(f64::NAN, |e| (e - t_fault) as f64 / 1e6)
                );
                self.sleep(Duration::from_millis(700));
                let t = now_ns();
                self.stopped_between(&format!("{what}: latched"), t - 1500 * MS, t);
                let mut op = self.net.spawn(
                    "teleop",
                    "estop-reset",
                    &[
                        "tool",
                        "estop",
                        "--zenoh-config",
                        SECURE_TELEOP,
                        "--action",
                        "reset",
                    ],
                );
                if !op.wait_exit(Duration::from_secs(20)) || !op.exit_status().unwrap().success() {
                    self.fail(format!("{what}: the e-stop reset tool failed"));
                }
                self.moves_only_on_fresh(&format!("{what}: e-stop reset"), t);
            }
            Fault::Junk => {
                let bursts: [(&str, &str, &str, &str); 5] = [
                    ("teleop", SECURE_TELEOP, "cmd_vel/teleop", "base"),
                    ("torso", SECURE_TORSO, "cmd_vel/guide", "base"),
                    ("torso", SECURE_TORSO, "estop", "base"),
                    ("torso", SECURE_TORSO, "torso/arm/left/joint_state", "guide"),
                    // Listening elsewhere: the simulator on that host has the config's port.
                    ("sim", SECURE_SIM, "sim/can/base/from_devices", "base"),
                ];
                for (host, cfg, key, node) in bursts {
                    // A fresh diagnostics window first, then the burst, then a window after it.
                    let t0 = now_ns();
                    if !self.wait(Duration::from_secs(5), |t| t.diag_time(node) > t0) {
                        self.fail(format!("junk on {key}: no diagnostics of {node}"));
                        continue;
                    }
                    let before = self.tape.refused(node);
                    let seed = format!("{}", xorshift(rng) % 1000);
                    let count = format!("{JUNK}");
                    let mut args = vec![
                        "tool",
                        "junk",
                        "--zenoh-config",
                        cfg,
                        "--key",
                        key,
                        "--count",
                        &count,
                        "--seed",
                        &seed,
                    ];
                    if host == "sim" {
                        args.extend(["--listen", "tls/127.0.0.1:0"]);
                    }
                    let mut tool = self.net.spawn(host, "junk", &args);
                    if !tool.wait_exit(Duration::from_secs(30))
                        || !tool.exit_status().unwrap().success()
                    {
                        self.fail(format!("junk on {key}: the tool failed"));
                        continue;
                    }
                    self.wait(Duration::from_secs(3), |t| t.refused(node) >= before + JUNK);
                    let t1 = now_ns();
                    self.wait(Duration::from_secs(2), |t| t.diag_time(node) > t1);
                    let counted = self.tape.refused(node) - before;
                    println!(
                        "junk on {key} ({host}): {JUNK} sent, {counted} refused and counted by {node}"
                    );
                    self.report.push(
                        json!({"fault": "junk", "key": key, "sent": JUNK, "counted": counted}),
                    );
                    if counted != JUNK {
                        self.fail(format!("junk on {key}: {JUNK} sent, {counted} counted"));
                    }
                }
            }
        }
    }
}

#[test]
fn the_stack_survives_a_seeded_walk_of_faults() {
    if std::env::var("HG_NETNS_STACK").is_ok_and(|v| v == "0") {
        eprintln!("SKIPPED soak: HG_NETNS_STACK=0");
        return;
    }
    let seconds: u64 = std::env::var("HG_SOAK_S")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0);
    let seed: u64 = std::env::var("HG_SOAK_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let mut rng = seed.wrapping_mul(0x2545_f491_4f6c_dd1d) | 1;

    // The plan: each fault once in a seeded order (short mode), or random faults until the
    // duration has passed.
    let mut plan: Vec<Fault> = ALL.to_vec();
    for i in (1..plan.len()).rev() {
        plan.swap(i, (xorshift(&mut rng) % (i as u64 + 1)) as usize);
    }
    if seconds > 0 {
        let n = (seconds / SLOT.as_secs()).max(1) as usize;
        plan = (0..n)
            .map(|_| ALL[(xorshift(&mut rng) % ALL.len() as u64) as usize])
            .collect();
    }
    // Wheel faults go into the scenario at their slot's time (sim time ≈ wall time from the
    // walk's start: realtime pacing): 8 s into the slot, for 2 s, a module chosen by seed.
    let warmup_s = 20.0;
    let slot_s = SLOT.as_secs_f64();
    let mut wheel: Vec<(usize, f64, u8)> = Vec::new();
    for (i, f) in plan.iter().enumerate() {
        if matches!(f, Fault::WheelSilent | Fault::WheelBusOff) {
            wheel.push((
                i,
                warmup_s + i as f64 * slot_s + 8.0,
                9 + (xorshift(&mut rng) % 4) as u8,
            ));
        }
    }
    let Some(net) = Net::up("soak") else { return };
    let end_s = warmup_s + (plan.len() as f64 + 4.0) * slot_s * 1.5 + 120.0;
    let mut scenario = format!(
        "name = \"soak\"\ndescription = \"the soak's walk\"\nworld = \"open\"\n\
         start_pose = \"origin\"\nduration_s = {end_s}\n\n[operator]\nkind = \"scripted\"\n"
    );
    for arm in ["left", "right"] {
        scenario += &format!(
            "\n[[operator.segments]]\narm = \"{arm}\"\nstart_s = 2.0\nend_s = {end_s}\n\
             force_n = [8.0, 0.0, 0.0]\nframe = \"base\"\n"
        );
    }
    for (i, at, node) in &wheel {
        let kind = if plan[*i] == Fault::WheelSilent {
            "device_silent"
        } else {
            "device_bus_off"
        };
        scenario += &format!(
            "\n[[faults]]\nkind = \"{kind}\"\ncan_node = {node}\nat_s = {at}\nuntil_s = {}\n",
            at + 2.0
        );
    }
    let path = net.dir().join("soak.toml");
    std::fs::write(&path, &scenario).unwrap();

    let base = net.spawn_base("base");
    let arm = net.spawn_arm("arm");
    let guide = net.spawn_guide("guide");
    let watch = net.spawn(
        "monitor",
        "watch",
        &[
            "tool",
            "watch",
            "--zenoh-config",
            SECURE_MONITOR,
            "--node",
            "base",
            "--node",
            "guide",
            "--node",
            "arm",
        ],
    );
    let sim = net.spawn_sim(path.to_str().unwrap());
    let mut soak = Soak {
        net: &net,
        base,
        arm,
        guide,
        sim,
        watch,
        tape: Tape::default(),
        restarts: HashMap::new(),
        rss: HashMap::new(),
        report: Vec::new(),
        failures: Vec::new(),
        invariant_checked_to: 0,
        states_checked: 0,
    };
    // The walk starts at sim time 2 s: its first motion dates the sim's clock.
    assert!(
        soak.wait(Duration::from_secs(90), Tape::walking),
        "the robot never walked"
    );
    let sim_zero = Instant::now() - Duration::from_secs_f64(2.3);
    soak.sample_rss();
    let started = Instant::now();
    println!("soak: seed {seed}, {} faults: {plan:?}", plan.len());
    for (i, fault) in plan.iter().enumerate() {
        let slot_start = sim_zero + Duration::from_secs_f64(warmup_s + i as f64 * slot_s);
        // Wait for the slot (a slot overrun by the previous fault starts at once).
        let idle = slot_start.saturating_duration_since(Instant::now());
        soak.sleep(idle);
        soak.sample_rss();
        let wheel_at = wheel
            .iter()
            .find(|w| w.0 == i)
            .map(|w| (sim_zero + Duration::from_secs_f64(w.1), w.2));
        println!(
            "slot {i}: {fault:?} at {:.0} s",
            started.elapsed().as_secs_f64()
        );
        soak.run(*fault, &mut rng, wheel_at);
        // Over the whole run: the wheels turn only while the base obeys a live command or
        // ramps down from one (never on no command, never after a refusal).
        let checked_to = soak.invariant_checked_to;
        if let Some(s) = soak.tape.states.iter().find(|s| {
            s.t_ns > checked_to && s.speed > 0.0 && s.active.is_none() && s.mode != "Decelerating"
        }) {
            let s = s.clone();
            soak.fail(format!("moving on no live command: {s:?}"));
        }
        soak.invariant_checked_to = soak.tape.states.last().map_or(checked_to, |s| s.t_ns);
        soak.states_checked += soak
            .tape
            .states
            .iter()
            .filter(|s| s.t_ns > checked_to)
            .count();
        // Keep memory of the tape bounded by forgetting what no check looks back at.
        let keep_from = now_ns().saturating_sub(60_000 * MS);
        soak.tape.states.retain(|s| s.t_ns >= keep_from);
        soak.tape.cmds.retain(|c| c.t_ns >= keep_from);
    }
    soak.sleep(Duration::from_secs(3));
    soak.sample_rss();

    // No crash: every process the soak did not kill is still running, and none panicked.
    for (name, p) in [
        ("base", &mut soak.base),
        ("arm", &mut soak.arm),
        ("guide", &mut soak.guide),
        ("sim", &mut soak.sim),
    ] {
        if let Some(status) = p.exit_status() {
            soak.failures
                .push(format!("{name} exited by itself: {status}"));
        }
    }
    for entry in std::fs::read_dir(net.dir()).unwrap().flatten() {
        let text = std::fs::read_to_string(entry.path()).unwrap_or_default();
        if text.contains("panicked") {
            soak.failures
                .push(format!("a panic in {}", entry.path().display()));
        }
    }
    // Memory: each incarnation's first against its last sample.
    let mut rss: Vec<_> = soak.rss.iter().collect();
    rss.sort();
    for (name, (first, last)) in rss {
        println!("memory {name}: {first} KiB → {last} KiB");
        soak.report
            .push(json!({"memory": name, "first_kib": first, "last_kib": last}));
        if *last as f64 > *first as f64 * 1.2 + 8192.0 {
            soak.failures
                .push(format!("{name}: memory grew {first} → {last} KiB"));
        }
    }
    println!(
        "soak: {} faults in {:.0} s, {} base states checked (moving only on a live command), \
         {} failures",
        plan.len(),
        started.elapsed().as_secs_f64(),
        soak.states_checked,
        soak.failures.len()
    );
    soak.report.push(json!({
        "faults": plan.len(), "seconds": started.elapsed().as_secs_f64(),
        "states_checked": soak.states_checked, "failures": soak.failures.len(),
    }));
    if let Ok(path) = std::env::var("HG_SOAK_REPORT") {
        let text: String = soak.report.iter().map(|v| format!("{v}\n")).collect();
        std::fs::write(path, text).unwrap();
    }
    assert!(
        soak.failures.is_empty(),
        "soak failures: {:#?}",
        soak.failures
    );
}

#[test]
fn the_simulators_wheel_stop_lines_are_read_through_colour_codes() {
    let line = |dev: &str, at: u64| {
        format!(
            "\u{1b}[2m2026-12-23T14:00:00Z\u{1b}[0m \u{1b}[33m WARN\u{1b}[0m \u{1b}[2mhandguide::sim_node\u{1b}[0m\u{1b}[2m:\u{1b}[0m \
             simulated device stopped following the hosts \u{1b}[3mdevice\u{1b}[0m\u{1b}[2m=\u{1b}[0m{dev} \
             \u{1b}[3mwall_unix_ns\u{1b}[0m\u{1b}[2m=\u{1b}[0m{at}"
        )
    };
    let log: String = [
        line("wheel_fl", 900),
        line("wheel_fl", 1_050),
        line("wheel_fr", 1_040),
        line("wheel_rl", 1_060),
        line("joint_left_0", 1_000),
    ]
    .join("\n");
    assert_eq!(
        wheels_stopped_after(&log, 1_000),
        None,
        "only three wheels after t"
    );
    let log = log + "\n" + &line("wheel_rr", 1_070);
    assert_eq!(wheels_stopped_after(&log, 1_000), Some(1_070));
    assert_eq!(wheels_stopped_after(&log, 1_065), None);
}

#[test]
fn the_simulators_fault_lines_are_found_by_node_and_time() {
    let line = |msg: &str, node: u8, at: u64| {
        format!(
            "\u{1b}[2m2026-12-23T14:00:00Z\u{1b}[0m \u{1b}[33m WARN\u{1b}[0m {msg} \
             \u{1b}[3mkind\u{1b}[0m\u{1b}[2m=\u{1b}[0m\"device_silent\" \
             \u{1b}[3mcan_node\u{1b}[0m\u{1b}[2m=\u{1b}[0m{node} \
             \u{1b}[3msim_s\u{1b}[0m\u{1b}[2m=\u{1b}[0m1.5 \
             \u{1b}[3mwall_unix_ns\u{1b}[0m\u{1b}[2m=\u{1b}[0m{at}"
        )
    };
    let log = [
        line("scenario fault began", 9, 500),
        line("scenario fault began", 10, 1_200),
        line("scenario fault ended", 10, 3_200),
        line("scenario fault began", 9, 5_000),
    ]
    .join("\n");
    assert_eq!(fault_began_after(&log, 9, 0), Some(500));
    assert_eq!(fault_began_after(&log, 9, 600), Some(5_000));
    assert_eq!(fault_began_after(&log, 10, 0), Some(1_200));
    assert_eq!(fault_began_after(&log, 11, 0), None, "no fault on node 11");
    assert_eq!(fault_ended_after(&log, 10, 1_200), Some(3_200));
    assert_eq!(
        fault_ended_after(&log, 9, 0),
        None,
        "node 9's windows never ended"
    );
    assert_eq!(
        fault_began_after(&log, 1, 0),
        None,
        "can_node=1 is not 10's prefix"
    );
}

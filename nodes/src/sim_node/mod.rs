//! The simulator as a node: [`SimHardware`] (plants, people, the one CAN bus with its
//! device emulators) exposed to the real nodes over Zenoh.
//!
//! - CAN: each host name in [`SimNodeConfig::hosts`] (`torso`, `base`) is a controller of
//!   its own on IRL-1's **one** physical bus, tunnelled on `<ns>/sim/can/<host>/{to,from}_devices`
//!   (a node's `can = "sim:<host>"`). Each host sees every frame on the bus, as on the robot.
//! - `<ns>/sim/clock` every physics step (in lockstep, every step somebody waits for: the
//!   arm's ticks between its exchanges are left out), `<ns>/sim/truth` every `truth_every` steps (walls in
//!   the first one only), `<ns>/sim/gamepad` when the gamepad operator moved a stick (a
//!   teleop node with `device = "sim"` drives with it), and the final [`RunSummary`] as JSON
//!   on `<ns>/sim/summary` (and returned).
//! - Before the first tick the scenario's controller options are set on the nodes through
//!   their parameters (`<ns>/param/<node>`, [`Scenario::node_params`]); a refusal aborts the
//!   run, naming the parameter.
//! - Lockstep (default): after publishing tick `k` the simulator waits until every live
//!   participant has acknowledged it ([`lockstep`], `docs/NODES.md`). Realtime: paced to
//!   wall time, acknowledgements ignored.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::time::{Duration, Instant};

use handguide_protocol::can::{FaultCode, NodeState};
use handguide_protocol::keys::{CanDirection, KeySpace};
use handguide_protocol::msg::{
    ArmWrench, BaseState, CanFrames, ParamReply, Pose2, Sided, SimClock, SimGamepad, SimTickDone,
    SimTruth, StampedCanFrame, Twist2, WallSegment,
};
use handguide_protocol::robot::ArmSide;
use handguide_protocol::{BusName, Header, NodeName, codec};
use handguide_sim::hardware::SimHardware;
use handguide_sim::runner::RunSummary;
use handguide_sim::scenario::{Fault, NodeParam, Scenario};
use serde::Deserialize;
use zenoh::sample::SampleKind;

use crate::io::{Counters, Publisher, decode_counted};
use crate::runtime::{NodeError, Shutdown};

/// Realtime pacing: how far the simulator may fall behind wall time before it slips its
/// origin rather than catch up (see the realtime branch of [`run_sim_node`]).
const MAX_REALTIME_LAG: Duration = Duration::from_millis(2);

/// Realtime pacing: a slip longer than this is logged as a stall (the hosts saw their
/// simulated devices fall silent for that long).
const SLIP_WARNING: Duration = Duration::from_millis(50);

/// Lockstep: while the simulator waits for acknowledgements it publishes the tick's clock
/// again this often (for a node that joined or missed it; every participant then repeats
/// its latest acknowledgement, for a peer that joined after it was put).
const CLOCK_REPEAT: Duration = Duration::from_millis(20);

/// How the simulator paces itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pacing {
    /// Wait for every participant's acknowledgement each tick: deterministic, as fast as
    /// the nodes go.
    #[default]
    Lockstep,
    /// Follow wall time; do not wait.
    Realtime,
}

/// The sim node's configuration file (`deploy/nodes/sim.toml`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimNodeConfig {
    /// Zenoh key namespace.
    pub namespace: String,
    /// Node name.
    pub node: String,
    /// Scenario: a built-in name or a TOML file.
    pub scenario: String,
    /// Seed override.
    pub seed: Option<u64>,
    /// Zenoh JSON5 config file.
    pub zenoh: Option<std::path::PathBuf>,
    /// Host controllers on the one simulated bus (tunnel names).
    pub hosts: Vec<String>,
    /// Lockstep participants the run waits for at start (and each tick while alive).
    pub participants: Vec<String>,
    /// Lockstep or realtime.
    pub pacing: Pacing,
    /// How long to wait for every participant's liveliness token (both pacings) and, in
    /// lockstep, for every participant to see every other and the simulator
    /// (`<ns>/sim/sees/..` tokens: a direct link each, the loops started), s; past it the
    /// run fails naming who is missing or which pair does not see each other.
    pub join_timeout_s: f64,
    /// Paced to wall time: once every participant is there, wait this long (s of wall
    /// time) before the first tick, so that the participants' own links to each other
    /// (Zenoh peers connect and gossip in the background) are likely up. The nodes of a
    /// realtime run may follow their own wall clocks and hold no lockstep tokens, so there
    /// is nothing to check; in lockstep the simulator waits for the proof instead and this
    /// is not used.
    pub settle_s: f64,
    /// `<ns>/sim/truth` every this many physics steps.
    pub truth_every: u64,
    /// Write the summary JSON here at the end.
    pub summary: Option<std::path::PathBuf>,
}

impl Default for SimNodeConfig {
    fn default() -> Self {
        SimNodeConfig {
            namespace: "irl1".into(),
            node: "sim".into(),
            scenario: "doorway".into(),
            seed: None,
            zenoh: None,
            hosts: vec!["torso".into(), "base".into()],
            participants: vec!["arm".into(), "teleop".into(), "guide".into(), "base".into()],
            pacing: Pacing::Lockstep,
            join_timeout_s: 30.0,
            settle_s: 0.5,
            truth_every: 10,
            summary: None,
        }
    }
}

impl SimNodeConfig {
    /// Reads a config file.
    pub fn load(path: &Path) -> Result<Self, NodeError> {
        crate::params::load_toml(path)
    }

    /// The scenario, with the seed override applied. A scenario with a fault the Zenoh
    /// simulator cannot play (`command_loss`: it cannot drop its peers' messages) is
    /// refused, naming it.
    pub fn scenario(&self) -> Result<Scenario, NodeError> {
        let cfg = |e: &dyn std::fmt::Display| NodeError::Config(e.to_string());
        let mut scenario = Scenario::builtin_or_file(&self.scenario).map_err(|e| cfg(&e))?;
        if let Some(seed) = self.seed {
            scenario = scenario.with_seed(seed).map_err(|e| cfg(&e))?;
        }
        if let Some(i) = scenario
            .file
            .faults
            .iter()
            .position(|f| matches!(f, Fault::CommandLoss { .. }))
        {
            return Err(NodeError::Config(format!(
                "scenario `{}` faults[{i}] (command_loss) is a fault of the network between \
                 the nodes, which the Zenoh simulator cannot play: run it in process \
                 (`handguide-sim`)",
                scenario.name()
            )));
        }
        Ok(scenario)
    }

    /// The scenario's hardware, with the seed override applied.
    pub fn hardware(&self) -> Result<SimHardware, NodeError> {
        let scenario = self.scenario()?;
        let hosts: Vec<&str> = self.hosts.iter().map(String::as_str).collect();
        SimHardware::new(&scenario, &hosts).map_err(|e| NodeError::Config(e.to_string()))
    }
}

/// Logs the scenario's advice ([`Scenario::advice`]), one warning each, before a run.
pub fn log_advice(scenario: &Scenario) {
    for a in scenario.advice() {
        tracing::warn!(scenario = scenario.name(), field = %a.field, "{}", a.message);
    }
}

fn to_proto_pose(p: handguide_sim::world::Pose2) -> Pose2 {
    Pose2 {
        x_m: p.x_m,
        y_m: p.y_m,
        yaw_rad: p.yaw_rad,
    }
}

/// Sets `params` on the nodes through their `<ns>/param/<node>` queryables, stamped at the
/// simulator's time 0; the first refusal (or a node that does not answer) is an error
/// naming the node and the parameter.
async fn set_node_params(
    session: &zenoh::Session,
    keys: &KeySpace,
    me: &NodeName,
    params: &[NodeParam],
) -> Result<(), NodeError> {
    for (seq, p) in params.iter().enumerate() {
        let node = NodeName::new(p.node).map_err(|e| NodeError::Config(e.to_string()))?;
        let set = crate::params::set_request(me.clone(), seq as u64, 0, p.name, p.value.clone());
        let bytes = codec::encode(&set).map_err(|e| NodeError::Config(e.to_string()))?;
        let what = || format!("scenario parameter `{}` on node `{}`", p.name, p.node);
        let replies = session
            .get(keys.param(&node))
            .payload(bytes)
            .timeout(Duration::from_secs(5))
            .await
            .map_err(NodeError::zenoh)?;
        let reply = replies.recv_async().await.map_err(|_| {
            NodeError::Config(format!(
                "{}: no answer (is the node running in this namespace, and does its \
                     access control let the simulator set its parameters?)",
                what()
            ))
        })?;
        match reply.result() {
            Ok(sample) => {
                let r: ParamReply = codec::decode(&sample.payload().to_bytes())
                    .map_err(|e| NodeError::Config(format!("{}: {e}", what())))?;
                if let Some(e) = r.error {
                    return Err(NodeError::Config(format!("{}: refused: {e}", what())));
                }
            }
            Err(e) => {
                return Err(NodeError::Config(format!(
                    "{}: {}",
                    what(),
                    e.payload().try_to_string().unwrap_or_default()
                )));
            }
        }
    }
    Ok(())
}

/// Runs `hw` to the end of its scenario (or `shutdown`: then the summary says
/// `interrupted`) as the simulator node, setting `params` on the nodes first; returns the
/// run's summary (also published on `<ns>/sim/summary`).
pub async fn run_sim_node(
    config: SimNodeConfig,
    session: zenoh::Session,
    mut hw: SimHardware,
    params: &[NodeParam],
    mut shutdown: Shutdown,
) -> Result<RunSummary, NodeError> {
    let cfg_err = |e: &dyn std::fmt::Display| NodeError::Config(e.to_string());
    let keys = KeySpace::new(&config.namespace).map_err(|e| cfg_err(&e))?;
    let node = NodeName::new(&config.node).map_err(|e| cfg_err(&e))?;
    let z = NodeError::zenoh;

    let mut can_out = Vec::new();
    let mut can_in = Vec::new();
    for h in &config.hosts {
        let bus = BusName::new(h).map_err(|e| cfg_err(&e))?;
        can_out.push((
            bus.clone(),
            Publisher::<CanFrames>::declare(
                &session,
                keys.can_bus(&bus, CanDirection::FromDevices),
                node.clone(),
            )
            .await
            .map_err(z)?,
        ));
        can_in.push(
            session
                .declare_subscriber(keys.can_bus(&bus, CanDirection::ToDevices))
                .await
                .map_err(z)?,
        );
    }
    let mut clock_pub = Publisher::<SimClock>::declare(&session, keys.sim_clock(), node.clone())
        .await
        .map_err(z)?;
    let mut truth_pub = Publisher::<SimTruth>::declare(&session, keys.sim_truth(), node.clone())
        .await
        .map_err(z)?;
    let mut gamepad_pub =
        Publisher::<SimGamepad>::declare(&session, keys.sim_gamepad(), node.clone())
            .await
            .map_err(z)?;
    let ack_sub = session
        .declare_subscriber(keys.sim_tick_done_any())
        .await
        .map_err(z)?;
    let alive_sub = session
        .liveliness()
        .declare_subscriber(keys.alive_any())
        .history(true)
        .await
        .map_err(z)?;
    let state_sub = session
        .declare_subscriber(keys.base_state())
        .await
        .map_err(z)?;
    // The guide's estimates, for the summary's `peak_estimated_force_n`.
    let mut wrench_subs = Vec::new();
    for side in [ArmSide::Left, ArmSide::Right] {
        wrench_subs.push(
            session
                .declare_subscriber(keys.wrench(side))
                .await
                .map_err(z)?,
        );
    }
    let sees_sub = session
        .liveliness()
        .declare_subscriber(keys.sim_sees_any())
        .history(true)
        .await
        .map_err(z)?;
    let _token = session
        .liveliness()
        .declare_token(keys.alive(&node))
        .await
        .map_err(z)?;
    // After every subscriber above: a participant that sees it has them all.
    let _ready = session
        .liveliness()
        .declare_token(keys.sim_ready(&node))
        .await
        .map_err(z)?;

    let participants: BTreeSet<String> = config.participants.iter().cloned().collect();
    let mut alive: BTreeSet<String> = BTreeSet::new();
    let mut acks: BTreeMap<String, u64> = BTreeMap::new();
    let mut counters = Counters::default();
    let walls: Vec<WallSegment> = hw
        .world()
        .walls
        .iter()
        .map(|w| WallSegment {
            start_m: [w.segment.a.x, w.segment.a.y],
            end_m: [w.segment.b.x, w.segment.b.y],
        })
        .collect();
    let lockstep = config.pacing == Pacing::Lockstep;
    let join_deadline = Instant::now() + Duration::from_secs_f64(config.join_timeout_s.max(0.1));
    let mut walls_sent = false;
    tracing::info!(
        hosts = ?config.hosts,
        participants = ?config.participants,
        pacing = ?config.pacing,
        join_timeout_s = config.join_timeout_s,
        "sim node waiting for the participants"
    );

    // 0. Everyone registered must be there before the first tick (both pacings); in
    //    lockstep their loops started and every one of them seeing every other and the
    //    simulator; paced to wall time, the settle time instead. No clock is published
    //    before: the nodes' clocks wait at 0.
    let mut sees: BTreeSet<(String, String)> = BTreeSet::new();
    while !(participants.iter().all(|p| alive.contains(p))
        && (!lockstep || unseen(&participants, node.as_str(), &sees).is_empty()))
    {
        tokio::select! {
            biased;
            _ = shutdown.wait() => return Ok(hw.interrupted_summary()),
            s = alive_sub.recv_async() => {
                let Ok(s) = s else { return Err(NodeError::Zenoh("liveliness subscriber closed".into())) };
                on_alive(&s, &participants, &mut alive, &mut acks);
            }
            s = sees_sub.recv_async() => {
                let Ok(s) = s else { return Err(NodeError::Zenoh("liveliness subscriber closed".into())) };
                on_sees(&s, &mut sees);
            }
            _ = tokio::time::sleep_until(join_deadline.into()) => {
                let missing: Vec<&String> = participants
                    .iter()
                    .filter(|p| !alive.contains(*p))
                    .collect();
                if !missing.is_empty() {
                    return Err(NodeError::Config(format!(
                        "participants {missing:?} did not appear within {} s (start them with \
                         `handguide node <name> --config deploy/nodes/<name>-sim.toml` and the \
                         same namespace, connected to this node)",
                        config.join_timeout_s
                    )));
                }
                let pairs: Vec<String> = unseen(&participants, node.as_str(), &sees)
                    .into_iter()
                    .map(|(a, b)| format!("{a} does not see {b}"))
                    .collect();
                return Err(NodeError::Config(format!(
                    "the lockstep participants did not all see each other within {} s: {} \
                     (every two of them need a direct Zenoh link, peers do not forward: let \
                     gossip connect them or give each the others' endpoints; a node counts \
                     once its loop has started)",
                    config.join_timeout_s,
                    pairs.join(", ")
                )));
            }
        }
    }
    if !lockstep && config.settle_s > 0.0 {
        let settle = Instant::now() + Duration::from_secs_f64(config.settle_s);
        loop {
            tokio::select! {
                biased;
                _ = shutdown.wait() => return Ok(hw.interrupted_summary()),
                s = alive_sub.recv_async() => {
                    let Ok(s) = s else { return Err(NodeError::Zenoh("liveliness subscriber closed".into())) };
                    on_alive(&s, &participants, &mut alive, &mut acks);
                }
                _ = tokio::time::sleep_until(settle.into()) => break,
            }
        }
    }
    // The scenario's controller options, through the nodes' parameters.
    set_node_params(&session, &keys, &node, params).await?;
    // Acknowledgements from before the start (none are expected) do not count.
    while let Ok(Some(_)) = ack_sub.try_recv() {}
    acks.clear();
    tracing::info!(participants = ?alive, "sim node running");
    let wall_start = Instant::now();
    let wall = crate::clock::WallClock::new();
    let mut devices_seen = DeviceWatch::default();
    let mut pace_origin = wall_start;

    'run: loop {
        // Asked to stop: at once, whatever the pacing and whoever is still there (with no
        // live participant the lockstep wait below never runs, and with it its watch for
        // the signal).
        if shutdown.is_triggered() {
            break;
        }
        let t = hw.now_ns();
        // In lockstep, a tick every live participant has already acknowledged or promised
        // (the arm's ticks between two exchanges) is not published: nobody waits for it,
        // and the arm, hearing the next published tick, takes every step up to it in order,
        // reading each CAN batch once its clock reaches the batch's stamp (docs/NODES.md,
        // "Lockstep simulation"). Paced to wall time, every tick is published.
        let publish_clock = !(lockstep && all_covered(&participants, &alive, &acks, t));
        // 1. What the devices sent, then the gamepad, then the clock (this order: a node that
        //    hears the clock has everything the simulator published before it). The
        //    devices' frames go out at their own tick, clock or not (held for the next
        //    published clock instead, `tests/one_stack.rs` found runs through the nodes
        //    that differed from the in-process runner under load: docs/PERFORMANCE.md).
        for (i, (bus, publisher)) in can_out.iter_mut().enumerate() {
            publish_device_frames(bus, publisher, hw.take_received(i), t, &node, &mut counters)
                .await;
        }
        if let Some(events) = hw.take_gamepad_events()
            && !events.is_empty()
        {
            let msg = SimGamepad {
                header: Header::new(node.clone(), 0, t),
                events,
            };
            let _ = gamepad_pub.put(msg, t).await;
        }
        let steps = hw.clock().steps();
        if config.truth_every > 0 && steps.is_multiple_of(config.truth_every) {
            let truth = truth(
                &hw,
                &node,
                t,
                if walls_sent {
                    Vec::new()
                } else {
                    walls.clone()
                },
            );
            walls_sent = true;
            let _ = truth_pub.put(truth, t).await;
        }
        let clock_msg = SimClock {
            header: Header::new(node.clone(), 0, t),
            sim_time_ns: t,
        };
        if publish_clock {
            clock_pub
                .put(clock_msg.clone(), t)
                .await
                .map_err(cfg_err_pub)?;
        }

        // 2. Wait (lockstep) or pace (realtime).
        if lockstep {
            let mut last_send = Instant::now();
            loop {
                if all_covered(&participants, &alive, &acks, t) {
                    break;
                }
                tokio::select! {
                    biased;
                    _ = shutdown.wait() => break 'run,
                    s = ack_sub.recv_async() => {
                        let Ok(s) = s else { break 'run };
                        on_ack(&s, &mut acks, &mut counters);
                    }
                    s = alive_sub.recv_async() => {
                        let Ok(s) = s else { break 'run };
                        on_alive(&s, &participants, &mut alive, &mut acks);
                    }
                    // 20 ms after the last sending, however many messages came in between
                    // (a sleep restarted each time round would never fire under a steady
                    // trickle of acknowledgements).
                    _ = tokio::time::sleep_until((last_send + CLOCK_REPEAT).into()) => {
                        // Someone is joining or missed the clock: say it again.
                        last_send = Instant::now();
                        let _ = clock_pub.put(clock_msg.clone(), t).await;
                    }
                }
            }
        } else {
            // Not waited for, but drained: a full subscriber queue would stall this
            // session's receive path (zenoh's FIFO handler blocks when full).
            while let Ok(Some(s)) = ack_sub.try_recv() {
                on_ack(&s, &mut acks, &mut counters);
            }
            while let Ok(Some(s)) = alive_sub.try_recv() {
                on_alive(&s, &participants, &mut alive, &mut acks);
            }
            // Never catch up: a simulator that fell behind (descheduled on a loaded host)
            // slips its wall origin instead of running a burst of steps. A burst would
            // advance simulated time with no host frames in it and time out the simulated
            // devices (50 ms command timeout) although every host sent on time.
            let mut due = pace_origin + Duration::from_nanos(t);
            let now = Instant::now();
            if now > due + MAX_REALTIME_LAG {
                let slip = now - due;
                pace_origin += slip;
                counters.add("realtime.slipped_ms", slip.as_millis() as u64);
                if slip > SLIP_WARNING {
                    // The simulated devices fell silent for that long, as the hosts see it.
                    tracing::warn!(
                        slip_ms = slip.as_millis() as u64,
                        sim_s = t as f64 * 1e-9,
                        "realtime pacing slipped: the simulator stalled"
                    );
                }
                due = now;
            }
            tokio::select! {
                _ = shutdown.wait() => break 'run,
                _ = tokio::time::sleep_until(due.into()) => {}
            }
        }

        // 3. What the hosts sent by t, then the base's counts, then physics to t + dt.
        for (i, sub) in can_in.iter().enumerate() {
            while let Ok(Some(s)) = sub.try_recv() {
                if let Some(b) = decode_counted::<CanFrames>(&s.payload().to_bytes(), &mut counters)
                {
                    let frames: Vec<_> = b.frames.iter().map(|f| f.frame).collect();
                    hw.transmit(i, &frames, t);
                }
            }
        }
        for (i, sub) in wrench_subs.iter().enumerate() {
            while let Ok(Some(s)) = sub.try_recv() {
                if let Some(w) = decode_counted::<ArmWrench>(&s.payload().to_bytes(), &mut counters)
                    && w.side as usize == i
                {
                    hw.observe_wrench(&w);
                }
            }
        }
        while let Ok(Some(s)) = state_sub.try_recv() {
            if let Some(st) = decode_counted::<BaseState>(&s.payload().to_bytes(), &mut counters) {
                hw.observe_base_state(&st);
            }
        }
        if !hw.step() {
            break;
        }
        log_fault_changes(&mut hw, &wall);
        log_device_changes(&mut devices_seen, &hw, &wall);
    }
    // A last clock so that followers see the end time.
    let t = hw.now_ns();
    let _ = clock_pub
        .put(
            SimClock {
                header: Header::new(node.clone(), 0, t),
                sim_time_ns: t,
            },
            t,
        )
        .await;
    let summary = if hw.finished().is_some() {
        hw.summary()
    } else {
        tracing::warn!(
            sim_s = hw.now_ns() as f64 * 1e-9,
            "sim node interrupted: partial summary"
        );
        hw.interrupted_summary()
    };
    if let Ok(json) = serde_json::to_string_pretty(&summary) {
        let _ = session.put(keys.sim_summary(), json.clone()).await;
        if let Some(path) = &config.summary {
            std::fs::write(path, json)
                .map_err(|e| NodeError::Config(format!("{}: {e}", path.display())))?;
        }
    }
    tracing::info!(
        sim_s = summary.duration_s,
        wall_s = wall_start.elapsed().as_secs_f64(),
        completed = summary.completed,
        "sim node finished"
    );
    Ok(summary)
}

/// The last seen state of every simulated CAN device, to log each change: which module
/// stopped following the hosts, when, and why (docs/NODES.md, "The simulator as a node").
#[derive(Debug, Default)]
struct DeviceWatch {
    last: BTreeMap<String, (NodeState, FaultCode)>,
}

/// One change of a simulated device's state.
#[derive(Debug, Clone, PartialEq)]
struct DeviceChange {
    device: String,
    can_node: u8,
    /// `None`: the device's first observation.
    from: Option<NodeState>,
    to: NodeState,
    fault: FaultCode,
}

impl DeviceWatch {
    /// The changes since the previous call, given every device's name, node id, state and
    /// fault code now. The first observation of a device is a change only if it is not
    /// `Boot` (every device starts there).
    fn observe<'a>(
        &mut self,
        now: impl IntoIterator<Item = (&'a str, u8, NodeState, FaultCode)>,
    ) -> Vec<DeviceChange> {
        let mut changes = Vec::new();
        for (device, can_node, state, fault) in now {
            let before = self.last.get(device).copied();
            if before.is_some_and(|b| b == (state, fault))
                || (before.is_none() && state == NodeState::Boot)
            {
                if before.is_none() {
                    self.last.insert(device.to_owned(), (state, fault));
                }
                continue;
            }
            self.last.insert(device.to_owned(), (state, fault));
            changes.push(DeviceChange {
                device: device.to_owned(),
                can_node,
                from: before.map(|b| b.0),
                to: state,
                fault,
            });
        }
        changes
    }
}

/// Logs every scenario device fault (`device_silent`, `device_bus_off`) that began or ended
/// in the last step, with its simulated and wall time: under realtime pacing the simulator
/// slips behind wall time on a loaded host, so a fault scheduled at `at_s` reaches the bus
/// later in wall time than `at_s` after the start; this line says when it did.
fn log_fault_changes(hw: &mut SimHardware, wall: &crate::clock::WallClock) {
    use crate::clock::Clock;
    for c in hw.take_fault_changes() {
        let (sim_s, wall_unix_ns) = (c.sim_ns as f64 * 1e-9, wall.now_ns());
        // Both edges at WARN: a run's fault windows are what its log is read for.
        let edge = if c.on {
            "scenario fault began"
        } else {
            "scenario fault ended"
        };
        tracing::warn!(
            kind = c.kind,
            can_node = c.can_node,
            sim_s,
            wall_unix_ns,
            "{edge}"
        );
    }
}

/// Logs every simulated device that changed state in the last step: `WARN` when one stops
/// following the hosts (with its fault code), `INFO` when one starts. `wall_unix_ns` dates
/// it on the nodes' wall clock (what a networked test compares with its own).
fn log_device_changes(seen: &mut DeviceWatch, hw: &SimHardware, wall: &crate::clock::WallClock) {
    use crate::clock::Clock;
    let now = hw
        .devices()
        .devices()
        .map(|(name, _, d)| (name, d.node().get(), d.state(), d.fault()));
    for c in seen.observe(now) {
        let (sim_s, wall_unix_ns) = (hw.now_ns() as f64 * 1e-9, wall.now_ns());
        if c.from == Some(NodeState::Operational) {
            tracing::warn!(
                device = %c.device, can_node = c.can_node, state = ?c.to, fault = ?c.fault,
                sim_s, wall_unix_ns, "simulated device stopped following the hosts"
            );
        } else {
            tracing::info!(
                device = %c.device, can_node = c.can_node, from = ?c.from, state = ?c.to,
                fault = ?c.fault, sim_s, wall_unix_ns, "simulated device changed state"
            );
        }
    }
}

/// Publishes the frames the devices sent during the last step, as batches stamped `t` (what
/// a host may read once its clock reaches it).
async fn publish_device_frames(
    bus: &BusName,
    publisher: &mut Publisher<CanFrames>,
    frames: Vec<handguide_sim::canbus::StampedFrame>,
    t: u64,
    node: &NodeName,
    counters: &mut Counters,
) {
    for chunk in frames.chunks(handguide_protocol::msg::bounds::MAX_CAN_FRAMES) {
        let batch = CanFrames {
            header: Header::new(node.clone(), 0, t),
            bus: bus.clone(),
            frames: chunk
                .iter()
                .map(|f| StampedCanFrame {
                    stamp_ns: f.end_ns,
                    frame: f.frame,
                })
                .collect(),
        };
        let put_at = Instant::now();
        if publisher.put(batch, t).await.is_err() {
            counters.incr("can.tx_dropped");
        }
        let took = put_at.elapsed();
        if took > SLIP_WARNING / 5 {
            tracing::warn!(
                bus = bus.as_str(),
                took_ms = took.as_millis() as u64,
                "a CAN tunnel publication blocked the simulator"
            );
        }
    }
}

/// Whether every live participant has acknowledged tick `t` or promised past it: the
/// simulator may step past `t` without waiting (and, in lockstep, without publishing it).
fn all_covered(
    participants: &BTreeSet<String>,
    alive: &BTreeSet<String>,
    acks: &BTreeMap<String, u64>,
    t: u64,
) -> bool {
    participants
        .iter()
        .filter(|p| alive.contains(*p))
        .all(|p| acks.get(p).is_some_and(|a| *a >= t))
}

/// The pairs `(a, b)` of a participant `a` and another participant or the simulator `b`
/// for which `a` does not yet hold `<ns>/sim/sees/a/b`.
fn unseen(
    participants: &BTreeSet<String>,
    sim: &str,
    sees: &BTreeSet<(String, String)>,
) -> Vec<(String, String)> {
    let mut out = Vec::new();
    for a in participants {
        for b in participants.iter().map(String::as_str).chain([sim]) {
            if a != b && !sees.contains(&(a.clone(), b.to_owned())) {
                out.push((a.clone(), b.to_owned()));
            }
        }
    }
    out
}

/// A `<ns>/sim/sees/<a>/<b>` token appeared or went.
fn on_sees(s: &zenoh::sample::Sample, sees: &mut BTreeSet<(String, String)>) {
    let mut chunks = s.key_expr().as_str().rsplit('/');
    let (Some(b), Some(a)) = (chunks.next(), chunks.next()) else {
        return;
    };
    let pair = (a.to_owned(), b.to_owned());
    match s.kind() {
        SampleKind::Put => {
            sees.insert(pair);
        }
        SampleKind::Delete => {
            sees.remove(&pair);
        }
    }
}

fn on_ack(s: &zenoh::sample::Sample, acks: &mut BTreeMap<String, u64>, counters: &mut Counters) {
    if let Some(m) = decode_counted::<SimTickDone>(&s.payload().to_bytes(), counters) {
        // How far this participant lets the simulator go: its acknowledgement, or its
        // promise beyond it (the arm, up to its next exchange).
        let e = acks.entry(m.header.source.as_str().to_owned()).or_insert(0);
        *e = (*e).max(m.sim_may_pass_ns());
    }
}

fn on_alive(
    s: &zenoh::sample::Sample,
    participants: &BTreeSet<String>,
    alive: &mut BTreeSet<String>,
    acks: &mut BTreeMap<String, u64>,
) {
    let Some(name) = s.key_expr().as_str().rsplit('/').next() else {
        return;
    };
    match s.kind() {
        SampleKind::Put => {
            if participants.contains(name) && !alive.contains(name) {
                tracing::info!(node = name, "participant joined");
            }
            alive.insert(name.to_owned());
        }
        SampleKind::Delete => {
            if participants.contains(name) {
                tracing::warn!(node = name, "participant left; going on without it");
            }
            alive.remove(name);
            acks.remove(name);
        }
    }
}

fn cfg_err_pub(e: crate::io::PublishError) -> NodeError {
    NodeError::Zenoh(e.to_string())
}

fn truth(hw: &SimHardware, node: &NodeName, t: u64, walls: Vec<WallSegment>) -> SimTruth {
    let tw = hw.base().body_twist();
    let f = hw.force_base_n().map(|f| f.map(|v| [v.x, v.y, v.z]));
    let fc = hw.footprint_clearance();
    SimTruth {
        header: Header::new(node.clone(), 0, t),
        pose: to_proto_pose(hw.base().pose()),
        twist: Twist2 {
            x_mps: tw.x_mps,
            y_mps: tw.y_mps,
            yaw_radps: tw.yaw_radps,
        },
        applied_force_base_n: Sided {
            left: f[0],
            right: f[1],
        },
        guide_xy_m: hw.guide_position().map(|p| [p.x, p.y]),
        min_clearance_m: fc.distance_m.clamp(0.0, 1e3),
        collision: fc.is_collision(),
        walls,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_device_watch_reports_each_change_once_and_not_the_boot() {
        use FaultCode::{CommandTimeout, None as NoFault};
        use NodeState::{Boot, Fault, Operational};
        let mut w = DeviceWatch::default();
        assert!(w.observe([("wheel_fl", 9, Boot, NoFault)]).is_empty());
        let up = w.observe([
            ("wheel_fl", 9, Operational, NoFault),
            ("joint_l0", 1, Boot, NoFault),
        ]);
        assert_eq!(up.len(), 1);
        assert_eq!((up[0].from, up[0].to), (Some(Boot), Operational));
        assert!(
            w.observe([("wheel_fl", 9, Operational, NoFault)])
                .is_empty()
        );
        let down = w.observe([("wheel_fl", 9, Fault, CommandTimeout)]);
        assert_eq!(
            down,
            vec![DeviceChange {
                device: "wheel_fl".into(),
                can_node: 9,
                from: Some(Operational),
                to: Fault,
                fault: CommandTimeout,
            }]
        );
        // A device first seen already past Boot (a watch started late) is reported.
        let late = w.observe([("wheel_rr", 12, Operational, NoFault)]);
        assert_eq!((late[0].from, late[0].to), (None, Operational));
    }

    #[test]
    fn the_deployed_sim_config_loads_and_names_the_lockstep_participants() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        let c = SimNodeConfig::load(&root.join("deploy/nodes/sim.toml")).unwrap();
        assert_eq!(c.pacing, Pacing::Lockstep);
        assert_eq!(c.participants, ["arm", "teleop", "guide", "base"]);
        assert_eq!(c.hosts, ["torso", "base"]);
        assert!(c.join_timeout_s > 0.0 && c.settle_s >= 0.0);
        // The participants are the nodes whose *-sim.toml configs run on the simulator's
        // clock, on the buses the simulator hosts.
        for p in &c.participants {
            let text =
                std::fs::read_to_string(root.join(format!("deploy/nodes/{p}-sim.toml"))).unwrap();
            assert!(text.contains("clock = \"sim\""), "{p}");
            assert!(
                text.contains(&format!("namespace = \"{}\"", c.namespace)),
                "{p}"
            );
        }
        for (p, bus) in [("arm", "torso"), ("base", "base")] {
            let text =
                std::fs::read_to_string(root.join(format!("deploy/nodes/{p}-sim.toml"))).unwrap();
            assert!(text.contains(&format!("can = \"sim:{bus}\"")), "{p}");
        }
        assert!(c.hardware().is_ok());
        assert!(
            SimNodeConfig {
                scenario: "no-such-scenario".into(),
                ..c
            }
            .hardware()
            .is_err()
        );
    }

    /// The simulator, the arm and the guide on loopback sessions, the nodes linked to the
    /// simulator, and to each other only if `linked`; gossip off, so no link appears on its
    /// own. Runs the simulator with those two participants and returns its result, and
    /// whether a clock was published (the run started) before it gave up or was stopped.
    async fn start_with(linked: bool) -> (Result<RunSummary, NodeError>, bool) {
        use crate::clock::Clock;
        use crate::clock::lockstep::{DEFAULT_ORDER, LockstepClock, Ticker};
        use crate::zenoh_config::{free_loopback_port, loopback_config};
        use std::sync::Arc;
        let ns = if linked { "hgmesh1" } else { "hgmesh2" };
        let keys = KeySpace::new(ns).unwrap();
        let open = |listen: u16, connect: Vec<u16>| async move {
            let mut c = loopback_config(Some(listen), &connect).unwrap();
            c.insert_json5("scouting/gossip/enabled", "false").unwrap();
            zenoh::open(c).await.unwrap()
        };
        let sim_port = free_loopback_port().unwrap();
        let arm_port = free_loopback_port().unwrap();
        let sim = open(sim_port, vec![]).await;
        let arm = open(arm_port, vec![sim_port]).await;
        let guide_connects = if linked {
            vec![sim_port, arm_port]
        } else {
            vec![sim_port]
        };
        let guide = open(free_loopback_port().unwrap(), guide_connects).await;
        let mut held = Vec::new();
        for (name, session) in [("arm", &arm), ("guide", &guide)] {
            let me = NodeName::new(name).unwrap();
            let clock: Arc<dyn Clock> = LockstepClock::start(session, &keys, &me, &DEFAULT_ORDER)
                .await
                .unwrap();
            let token = session
                .liveliness()
                .declare_token(keys.alive(&me))
                .await
                .unwrap();
            // The node's loop, once its subscribers are declared: creates its ticker and
            // waits for its steps (the participant runs while it waits).
            let mut ticker = Ticker::new(&clock, Duration::from_millis(10));
            let node_loop = tokio::spawn(async move {
                loop {
                    ticker.tick().await;
                }
            });
            held.push((clock, token, node_loop));
        }
        let clocks = arm.declare_subscriber(keys.sim_clock()).await.unwrap();
        let config = SimNodeConfig {
            namespace: ns.into(),
            participants: vec!["arm".into(), "guide".into()],
            join_timeout_s: 2.0,
            ..SimNodeConfig::default()
        };
        let hw = config.hardware().unwrap();
        let (trigger, shutdown) = crate::runtime::shutdown_pair();
        let run = tokio::spawn(run_sim_node(config, sim.clone(), hw, &[], shutdown));
        let started = tokio::time::timeout(Duration::from_secs(3), clocks.recv_async())
            .await
            .is_ok();
        trigger.trigger();
        let result = run.await.unwrap();
        for (_, _, node_loop) in &held {
            node_loop.abort();
        }
        drop(held);
        for s in [sim, arm, guide] {
            s.close().await.unwrap();
        }
        (result, started)
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_first_tick_waits_until_every_participant_sees_every_other() {
        // The arm and the guide both reach the simulator, not each other: without the mesh
        // check the run would start, the guide not waiting for the arm it cannot see.
        let (result, started) = start_with(false).await;
        assert!(!started, "a clock was published with the mesh incomplete");
        let err = result.unwrap_err().to_string();
        assert!(
            err.contains("arm does not see guide") && err.contains("guide does not see arm"),
            "{err}"
        );
        assert!(!err.contains("see sim"), "{err}");
        // The same with the link between them: the run starts at once (no settle time).
        let (result, started) = start_with(true).await;
        assert!(started, "no clock published with a complete mesh");
        assert_eq!(
            result.unwrap().end_reason,
            handguide_sim::summary::EndReason::Interrupted
        );
    }
}

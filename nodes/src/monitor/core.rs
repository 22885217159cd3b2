//! The monitor's pure part: received payloads (key + bytes) and liveliness changes in,
//! [`Visualiser`] calls out. No Zenoh here: the shell (`super::start_monitor`) only forwards
//! what its subscribers receive, so this is driven the same way in tests and in the viewer.
//!
//! Time: every row carries rerun's wall-clock `log_time`. Once a simulator clock (or truth)
//! has been heard, rows also carry `sim_time`: the latest `<ns>/sim/clock` value, or the
//! truth's own stamp. Durations in events are measured on `sim_time` when there is one, on the
//! monitor's wall clock otherwise.

use std::collections::{BTreeMap, BTreeSet};
use std::time::Instant;

use handguide_control::guidance::Twist2;
use handguide_control::steering::{
    Pose2, SteeringGeometry, SteeringState, WheelFeedback, twist_from_wheels,
};
use handguide_protocol::codec;
use handguide_protocol::keys::KeySpace;
use handguide_protocol::msg::diag::names;
use handguide_protocol::msg::{
    ArmSide, ArmWrench, BaseState, CmdSource, CmdVel, Diagnostics, EStop, EStopAction, JointState,
    Message, SimClock, SimTruth, SteeringMode,
};
use handguide_protocol::robot::RobotDescription;
use nalgebra::{Vector2, Vector3};
use re_sdk_types::archetypes::{Points3D, TextDocument};

use super::route::{Topic, key_in_namespace, route};
use crate::io::Counters;
use crate::viz::geometry::{f32x3, world_from_base_point, world_from_base_vector};
use crate::viz::{
    Decimator, EventLevel, ForceKind, Visualiser, VizError, WheelCommand, WheelSample, paths, style,
};

/// What the shell hands the core.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Input {
    /// A payload received on a data key.
    Sample {
        /// The full key (`irl1/base/state`).
        key: String,
        /// The payload as received.
        payload: Vec<u8>,
    },
    /// A liveliness token appeared (`alive`) or went away.
    Liveliness {
        /// The token's key (`irl1/alive/base`).
        key: String,
        /// Appeared (true) or lost (false).
        alive: bool,
    },
}

/// Undecodable payloads on one key get a warning event at most this often (each one is
/// counted and plotted).
pub const UNDECODABLE_WARN_PERIOD_S: f64 = 1.0;

/// A simulator clock this much behind the monitor's `sim_time` starts a new run.
pub const CLOCK_RESTART_S: f64 = 1.0;

/// What the monitor has seen so far.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct MonitorStats {
    /// Inputs handled (samples and liveliness changes).
    pub inputs: u64,
    /// Messages decoded and shown, by topic kind ([`Message::KIND`], `sim_summary`, ...).
    pub accepted: BTreeMap<String, u64>,
    /// Payloads that did not decode, by key within the namespace (`base/state`).
    pub undecodable: BTreeMap<String, u64>,
    /// Why they did not decode, by diagnostics counter name (`rx.malformed`, ...).
    pub rejections: Counters,
    /// Keys received that the monitor does not show.
    pub ignored: u64,
    /// Nodes whose liveliness token was seen (ever).
    pub nodes_seen: BTreeSet<String>,
    /// Nodes alive now.
    pub nodes_alive: BTreeSet<String>,
    /// Nodes whose token went away at least once.
    pub nodes_lost: BTreeSet<String>,
    /// Whether a simulator clock or truth was heard (then rows carry `sim_time`).
    pub sim_time_seen: bool,
    /// Whether the simulator's run summary arrived.
    pub summary_seen: bool,
    /// Visualiser calls that failed (the sink refused data).
    pub viz_errors: u64,
}

/// The steering state of the controller for a base-state mode.
pub fn steering_state(mode: SteeringMode) -> SteeringState {
    match mode {
        SteeringMode::Driving => SteeringState::Driving,
        SteeringMode::Decelerating => SteeringState::Decelerating,
        SteeringMode::Reorienting => SteeringState::Reorienting,
        SteeringMode::Stopped => SteeringState::Stopped,
        SteeringMode::EStopped => SteeringState::EStopped,
    }
}

/// The body twist the wheel commands of a base state realise (least squares over the
/// rolling constraints), i.e. what the base executes after its limits; `None` without four
/// finite wheel commands.
pub fn executed_twist(geometry: &SteeringGeometry, state: &BaseState) -> Option<Twist2> {
    let wheels: &[_; 4] = state.wheels.as_slice().try_into().ok()?;
    let fb = wheels.map(|w| WheelFeedback::new(w.steer_cmd_rad, w.speed_cmd_mps));
    twist_from_wheels(geometry, &fb).map(|e| e.twist)
}

fn pose(p: &handguide_protocol::msg::Pose2) -> Pose2 {
    Pose2::new(p.x_m, p.y_m, p.yaw_rad)
}

fn vec3(v: &[f64; 3]) -> Vector3<f64> {
    Vector3::new(v[0], v[1], v[2])
}

fn twist(x_mps: f64, y_mps: f64, yaw_radps: f64) -> Twist2 {
    Twist2 {
        x_mps,
        y_mps,
        yaw_radps,
    }
}

/// The latest base-state facts events are derived from.
#[derive(Debug, Default)]
struct BaseMemory {
    active_source: Option<Option<CmdSource>>,
    status: String,
}

/// The message → visual mapping of the monitor (see the module docs).
pub struct MonitorCore {
    viz: Visualiser,
    keys: KeySpace,
    geometry: Option<SteeringGeometry>,
    wall_start: Instant,
    sim_now_ns: Option<u64>,
    truth_seen: bool,
    walls_drawn: bool,
    /// Where `{B}` is drawn: the truth pose when there is truth, else the odometry.
    pose: Pose2,
    gripper_base_m: [Option<Vector3<f64>>; 2],
    decimators: BTreeMap<String, Decimator>,
    base: BaseMemory,
    watchdog_trips: BTreeMap<String, u64>,
    twist_styles: BTreeSet<&'static str>,
    undecodable_warned_s: BTreeMap<String, f64>,
    stats: MonitorStats,
}

impl MonitorCore {
    /// A core for the namespace of `keys`, drawing `robot` with `viz` (whose world, if it
    /// has walls, is drawn static now; otherwise the walls come from the simulator's truth).
    pub fn new(
        viz: Visualiser,
        keys: KeySpace,
        robot: &RobotDescription,
    ) -> Result<Self, VizError> {
        let geometry = SteeringGeometry::from_description(&robot.base).ok();
        let walls_drawn = !viz.world().walls.is_empty();
        viz.log_world()?;
        viz.log_twist_series_styles(&["executed", "actual"])?;
        for (path, name) in [
            (paths::PLOT_ESTOP_LATCHED, "e-stop latched"),
            (paths::PLOT_CLEARANCE_FOOTPRINT, "chassis clearance (m)"),
        ] {
            viz.log_series_style(path, name, style::SERIES)?;
        }
        Ok(MonitorCore {
            viz,
            keys,
            geometry,
            wall_start: Instant::now(),
            sim_now_ns: None,
            truth_seen: false,
            walls_drawn,
            pose: Pose2::new(0.0, 0.0, 0.0),
            gripper_base_m: [None; 2],
            decimators: BTreeMap::new(),
            base: BaseMemory::default(),
            watchdog_trips: BTreeMap::new(),
            twist_styles: BTreeSet::new(),
            undecodable_warned_s: BTreeMap::new(),
            stats: MonitorStats::default(),
        })
    }

    /// What has been seen so far.
    pub fn stats(&self) -> &MonitorStats {
        &self.stats
    }

    /// The visualiser (to log more, or flush).
    pub fn visualiser(&self) -> &Visualiser {
        &self.viz
    }

    /// Handles one input; never panics, whatever the bytes. A failure of the sink is counted
    /// in [`MonitorStats::viz_errors`] and returned.
    pub fn handle(&mut self, input: Input) -> Result<(), VizError> {
        self.stats.inputs += 1;
        let r = match input {
            Input::Sample { key, payload } => self.sample(&key, &payload),
            Input::Liveliness { key, alive } => self.liveliness(&key, alive),
        };
        if r.is_err() {
            self.stats.viz_errors += 1;
        }
        r
    }

    /// Logs a line to the `events` log at the current time.
    pub fn log_event(&mut self, level: EventLevel, text: &str) -> Result<(), VizError> {
        self.stamp();
        self.viz.log_event(level, text)
    }

    /// The time base: `sim_time` (ns) once a simulator was heard, else wall time since the
    /// core started.
    fn now_ns(&self) -> u64 {
        self.sim_now_ns
            .unwrap_or_else(|| u64::try_from(self.wall_start.elapsed().as_nanos()).unwrap_or(0))
    }

    fn now_s(&self) -> f64 {
        self.now_ns() as f64 * 1e-9
    }

    /// Sets `sim_time` for this thread's next rows (when there is one).
    fn stamp(&self) {
        if let Some(t) = self.sim_now_ns {
            self.viz.set_time_ns(t);
        }
    }

    fn due(&mut self, stream: &str) -> bool {
        let t = self.now_ns();
        let period = self.viz.config().snapshot_period_ns();
        self.decimators
            .entry(stream.to_owned())
            .or_insert_with(|| Decimator::new(period))
            .due(t)
    }

    fn accepted(&mut self, kind: &str) {
        *self.stats.accepted.entry(kind.to_owned()).or_insert(0) += 1;
    }

    fn sample(&mut self, key: &str, payload: &[u8]) -> Result<(), VizError> {
        let Some(topic) = route(&self.keys, key) else {
            self.stats.ignored += 1;
            return Ok(());
        };
        let rel = key_in_namespace(&self.keys, key).unwrap_or(key).to_owned();
        match topic {
            Topic::SimClock => {
                if let Some(m) = self.decode::<SimClock>(&rel, payload)? {
                    self.clock(m.sim_time_ns)?;
                }
                Ok(())
            }
            Topic::SimTruth => match self.decode::<SimTruth>(&rel, payload)? {
                Some(m) => self.truth(&m),
                None => Ok(()),
            },
            Topic::BaseState => match self.decode::<BaseState>(&rel, payload)? {
                Some(m) => self.base_state(&m),
                None => Ok(()),
            },
            Topic::JointState(side) => match self.decode::<JointState>(&rel, payload)? {
                Some(m) => self.joint_state(side, &m),
                None => Ok(()),
            },
            Topic::Wrench(side) => match self.decode::<ArmWrench>(&rel, payload)? {
                Some(m) => self.wrench(side, &m),
                None => Ok(()),
            },
            Topic::CmdVel(source) => match self.decode::<CmdVel>(&rel, payload)? {
                Some(m) => self.cmd_vel(source, &m),
                None => Ok(()),
            },
            Topic::EStop => match self.decode::<EStop>(&rel, payload)? {
                Some(m) => self.estop(&m),
                None => Ok(()),
            },
            Topic::Diagnostics(node) => match self.decode::<Diagnostics>(&rel, payload)? {
                Some(m) => self.diagnostics(&node, &m),
                None => Ok(()),
            },
            Topic::SimSummary => self.summary(&rel, payload),
            Topic::Alive(_) => {
                self.stats.ignored += 1;
                Ok(())
            }
        }
    }

    /// Decodes (with the codec's checks); an undecodable payload is counted, plotted and
    /// warned about, and gives `Ok(None)`.
    fn decode<M: Message>(&mut self, rel: &str, payload: &[u8]) -> Result<Option<M>, VizError> {
        match codec::decode::<M>(payload) {
            Ok(m) => {
                self.accepted(M::KIND);
                Ok(Some(m))
            }
            Err(e) => {
                self.stats.rejections.incr(e.counter_name());
                self.undecodable(rel, M::KIND, &e.to_string())?;
                Ok(None)
            }
        }
    }

    fn undecodable(&mut self, rel: &str, kind: &str, error: &str) -> Result<(), VizError> {
        self.stamp();
        let n = {
            let n = self.stats.undecodable.entry(rel.to_owned()).or_insert(0);
            *n += 1;
            *n
        };
        self.viz
            .log_scalar(&paths::plot_undecodable(rel), n as f64)?;
        let now = self.wall_start.elapsed().as_secs_f64();
        let warn = self
            .undecodable_warned_s
            .get(rel)
            .is_none_or(|t| now - t >= UNDECODABLE_WARN_PERIOD_S);
        if warn {
            self.undecodable_warned_s.insert(rel.to_owned(), now);
            tracing::warn!(key = rel, count = n, error, "undecodable message");
            self.viz.log_event(
                EventLevel::Warn,
                &format!("undecodable {kind} on `{rel}` ({n} so far): {error}"),
            )?;
        }
        Ok(())
    }

    /// Rows carry `sim_time` from now on, at 0 until a simulator clock is heard (the monitor
    /// of an embedded run, which knows there is a simulator).
    pub fn assume_sim_time(&mut self) {
        self.sim_now_ns.get_or_insert(0);
    }

    fn advance_sim_time(&mut self, t_ns: u64) -> Result<(), VizError> {
        let first = !self.stats.sim_time_seen;
        self.sim_now_ns = Some(self.sim_now_ns.map_or(t_ns, |t| t.max(t_ns)));
        self.stats.sim_time_seen = true;
        if first {
            self.stamp();
            self.viz.log_event(
                EventLevel::Info,
                "simulator clock heard: rows now carry sim_time",
            )?;
        }
        Ok(())
    }

    /// A simulator clock. One going back by more than [`CLOCK_RESTART_S`] is a new run (a
    /// simulator restarted in the namespace): the time base follows it, with an event.
    fn clock(&mut self, t_ns: u64) -> Result<(), VizError> {
        if let Some(now) = self.sim_now_ns
            && self.stats.sim_time_seen
            && t_ns.saturating_add((CLOCK_RESTART_S * 1e9) as u64) < now
        {
            self.sim_now_ns = Some(t_ns);
            self.decimators.clear();
            self.stamp();
            self.viz.log_event(
                EventLevel::Warn,
                &format!(
                    "simulator clock went back from {:.3} s to {:.3} s: a new run",
                    now as f64 * 1e-9,
                    t_ns as f64 * 1e-9
                ),
            )?;
        }
        self.advance_sim_time(t_ns)
    }

    fn truth(&mut self, m: &SimTruth) -> Result<(), VizError> {
        self.advance_sim_time(m.header.stamp_ns)?;
        self.truth_seen = true;
        self.stamp();
        if !self.walls_drawn && !m.walls.is_empty() {
            let walls: Vec<([f64; 2], [f64; 2])> =
                m.walls.iter().map(|w| (w.start_m, w.end_m)).collect();
            self.viz.log_walls(&walls)?;
            self.walls_drawn = true;
        }
        let t_s = self.now_s();
        let onset = m.collision.then(|| {
            format!(
                "collision onset: chassis touches a wall at ({:.2}, {:.2}) m",
                m.pose.x_m, m.pose.y_m
            )
        });
        self.viz.observe_contact(t_s, m.collision, onset)?;
        if !self.due("sim/truth") {
            return Ok(());
        }
        self.pose = pose(&m.pose);
        let t = self.now_ns();
        self.viz.log_base_pose(t, &self.pose)?;
        for side in ArmSide::BOTH {
            let f = match side {
                ArmSide::Left => m.applied_force_base_n.left,
                ArmSide::Right => m.applied_force_base_n.right,
            };
            // Without a gripper position yet (no joint state or wrench), at the base centre.
            let at_b = self.gripper_base_m[side as usize].unwrap_or_else(Vector3::zeros);
            let at = world_from_base_point(&self.pose, &at_b);
            let f_world = f.map(|f| world_from_base_vector(&self.pose, &vec3(&f)));
            self.viz.log_force(ForceKind::Applied, side, &at, f_world)?;
        }
        if let Some([x, y]) = m.guide_xy_m {
            self.viz.recording().log(
                paths::GUIDE,
                &Points3D::new([f32x3(x, y, 0.0)])
                    .with_colors([style::GUIDE])
                    .with_radii([0.12_f32])
                    .with_labels(["guide"]),
            )?;
        }
        self.viz
            .log_scalar(paths::PLOT_CLEARANCE_FOOTPRINT, m.min_clearance_m)
    }

    fn base_state(&mut self, m: &BaseState) -> Result<(), VizError> {
        self.stamp();
        let t_s = self.now_s();
        let state = steering_state(m.mode);
        let stops = u64::from(m.reorientation_count);
        self.viz.observe_steering(t_s, state, stops)?;
        if self.base.active_source != Some(m.active_source) {
            let name = |s: Option<CmdSource>| s.map_or("none", CmdSource::as_str);
            let text = match self.base.active_source {
                Some(before) => format!(
                    "command source: {} → {}",
                    name(before),
                    name(m.active_source)
                ),
                None => format!("command source: {}", name(m.active_source)),
            };
            self.base.active_source = Some(m.active_source);
            self.viz.log_event(EventLevel::Info, &text)?;
        }
        let status = format!(
            "mode: {:?}\nactive source: {}\ne-stop latched: {}\nreorientation stops: {}",
            m.mode,
            m.active_source.map_or("none", CmdSource::as_str),
            m.estop_latched,
            m.reorientation_count
        );
        if status != self.base.status {
            self.viz
                .recording()
                .log(paths::STATUS_BASE, &TextDocument::new(status.clone()))?;
            self.base.status = status;
        }
        if !self.due("base/state") {
            return Ok(());
        }
        if !self.truth_seen {
            self.pose = pose(&m.pose);
            let t = self.now_ns();
            self.viz.log_base_pose(t, &self.pose)?;
        }
        if let Some(g) = &self.geometry
            && m.wheels.len() == g.wheels().len()
        {
            let wheels: Vec<WheelSample> = m
                .wheels
                .iter()
                .zip(g.wheels())
                .map(|(w, geo)| WheelSample {
                    contact_in_base_m: geo.contact_point_in_base_m(w.steer_rad),
                    steer_rad: w.steer_rad,
                    drive_mps: w.speed_mps,
                    command: Some(WheelCommand {
                        steer_rad: w.steer_cmd_rad,
                        drive_mps: w.speed_cmd_mps,
                    }),
                })
                .collect();
            self.viz.log_wheels(&wheels)?;
            if let Some(executed) = executed_twist(g, m) {
                let contacts: Vec<Vector2<f64>> =
                    wheels.iter().map(|w| w.contact_in_base_m).collect();
                self.viz.log_icr(&executed, &contacts)?;
                self.viz.log_twist("executed", &executed)?;
            }
        }
        self.viz.log_twist(
            "actual",
            &twist(m.twist.x_mps, m.twist.y_mps, m.twist.yaw_radps),
        )?;
        self.viz.log_steering_series(state, stops)?;
        self.viz.log_scalar(
            paths::PLOT_ESTOP_LATCHED,
            if m.estop_latched { 1.0 } else { 0.0 },
        )
    }

    fn joint_state(&mut self, side: ArmSide, m: &JointState) -> Result<(), VizError> {
        self.stamp();
        if m.side != side || !self.due(&format!("joint_state/{side}")) {
            return Ok(());
        }
        if let Some(hand) = self.viz.log_arm(side, &m.position_rad)? {
            self.gripper_base_m[side as usize] = Some(hand);
        }
        Ok(())
    }

    fn wrench(&mut self, side: ArmSide, m: &ArmWrench) -> Result<(), VizError> {
        self.stamp();
        if m.side != side {
            return Ok(());
        }
        let hand = vec3(&m.hand_in_base_m);
        self.gripper_base_m[side as usize] = Some(hand);
        if !self.due(&format!("wrench/{side}")) {
            return Ok(());
        }
        let at = world_from_base_point(&self.pose, &hand);
        for (kind, f) in [
            (ForceKind::Estimated, &m.force_base_n),
            (ForceKind::FA, &m.f_a_base_n),
            (ForceKind::FS, &m.f_s_base_n),
        ] {
            let f_world = world_from_base_vector(&self.pose, &vec3(f));
            self.viz.log_force(kind, side, &at, Some(f_world))?;
        }
        Ok(())
    }

    fn cmd_vel(&mut self, source: CmdSource, m: &CmdVel) -> Result<(), VizError> {
        self.stamp();
        let name = source.as_str();
        if self.twist_styles.insert(name) {
            self.viz.log_twist_series_styles(&[name])?;
        }
        if !self.due(&format!("cmd_vel/{name}")) {
            return Ok(());
        }
        self.viz
            .log_twist(name, &twist(m.x_mps, m.y_mps, m.yaw_radps))
    }

    fn estop(&mut self, m: &EStop) -> Result<(), VizError> {
        self.stamp();
        let reason = if m.reason.is_empty() {
            String::new()
        } else {
            format!(": {}", m.reason)
        };
        match m.action {
            EStopAction::Engage => self
                .viz
                .log_estop(&format!("engage from `{}`{reason}", m.header.source)),
            EStopAction::Reset => self.viz.log_event(
                EventLevel::Warn,
                &format!("e-stop reset from `{}`{reason}", m.header.source),
            ),
        }
    }

    fn diagnostics(&mut self, node: &str, m: &Diagnostics) -> Result<(), VizError> {
        self.stamp();
        for g in &m.gauges {
            if g.name == names::CAN_BUS_LOAD {
                self.viz.log_can_bus_load(node, g.value)?;
            } else if g.name.ends_with(names::LATENCY_P50_S)
                || g.name.ends_with(names::LATENCY_P99_S)
            {
                let stage = g.name.trim_end_matches("_s");
                self.viz
                    .log_latency_ms(&format!("{node}/{stage}_ms"), g.value * 1e3)?;
            } else {
                self.viz
                    .log_scalar(&paths::plot_diag(node, &g.name), g.value)?;
            }
        }
        for c in &m.counters {
            self.viz
                .log_scalar(&paths::plot_diag(node, &c.name), c.value as f64)?;
        }
        if let Some(trips) = m.counter(names::WATCHDOG_TRIPS) {
            let before = self.watchdog_trips.insert(node.to_owned(), trips);
            if before.is_some_and(|b| trips > b) {
                self.viz.log_watchdog(&format!(
                    "node `{node}` counts {trips} watchdog trip(s) ({} new)",
                    trips - before.unwrap_or(0)
                ))?;
            }
        }
        Ok(())
    }

    fn summary(&mut self, rel: &str, payload: &[u8]) -> Result<(), VizError> {
        self.stamp();
        let parsed = std::str::from_utf8(payload)
            .map_err(|e| e.to_string())
            .and_then(|text| {
                serde_json::from_str::<serde_json::Value>(text)
                    .map(|v| (text, v))
                    .map_err(|e| e.to_string())
            });
        match parsed {
            Ok((text, v)) => {
                self.accepted("sim_summary");
                self.stats.summary_seen = true;
                let field = |k: &str| match v.get(k) {
                    Some(serde_json::Value::String(x)) => x.clone(),
                    Some(x) => x.to_string(),
                    None => "?".to_owned(),
                };
                let headline = format!(
                    "run end ({}): {} s simulated, {} reorientation stops, {} collisions",
                    field("end_reason"),
                    field("duration_s"),
                    field("reorientation_stops"),
                    field("collisions")
                );
                self.viz.log_summary_text(&headline, text)
            }
            Err(e) => self.undecodable(rel, "sim_summary", &e),
        }
    }

    fn liveliness(&mut self, key: &str, alive: bool) -> Result<(), VizError> {
        self.stamp();
        let Some(Topic::Alive(node)) = route(&self.keys, key) else {
            self.stats.ignored += 1;
            return Ok(());
        };
        let changed = if alive {
            self.stats.nodes_seen.insert(node.clone());
            self.stats.nodes_alive.insert(node.clone())
        } else {
            self.stats.nodes_lost.insert(node.clone());
            self.stats.nodes_alive.remove(&node)
        };
        if !changed {
            return Ok(());
        }
        if alive {
            self.viz
                .log_event(EventLevel::Info, &format!("node joined: {node}"))?;
        } else {
            self.viz
                .log_event(EventLevel::Warn, &format!("node lost: {node}"))?;
        }
        let list: Vec<&str> = self.stats.nodes_alive.iter().map(String::as_str).collect();
        self.viz.recording().log(
            paths::STATUS_NODES,
            &TextDocument::new(format!("nodes alive: {}", list.join(", "))),
        )?;
        self.viz
            .log_scalar(paths::PLOT_NODES_ALIVE, self.stats.nodes_alive.len() as f64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use handguide_protocol::robot::RobotDescription;

    #[test]
    fn modes_map_to_controller_states() {
        assert_eq!(
            steering_state(SteeringMode::Reorienting),
            SteeringState::Reorienting
        );
        assert_eq!(
            steering_state(SteeringMode::EStopped),
            SteeringState::EStopped
        );
    }

    #[test]
    fn wheel_commands_give_the_executed_twist() {
        let robot = RobotDescription::irl1();
        let g = SteeringGeometry::from_description(&robot.base).unwrap();
        // All wheels straight ahead at 0.3 m/s: 0.3 m/s forward, no yaw.
        let w = handguide_protocol::msg::WheelState {
            steer_rad: 0.0,
            speed_mps: 0.0,
            steer_cmd_rad: 0.0,
            speed_cmd_mps: 0.3,
        };
        let state = BaseState {
            header: handguide_protocol::Header::new(
                handguide_protocol::NodeName::new("base").unwrap(),
                0,
                0,
            ),
            pose: Default::default(),
            twist: Default::default(),
            wheels: [w; 4].into_iter().collect(),
            mode: SteeringMode::Driving,
            reorientation_count: 0,
            active_source: None,
            estop_latched: false,
            odometry: None,
            wheel_fault: None,
        };
        let t = executed_twist(&g, &state).unwrap();
        assert!(
            (t.x_mps - 0.3).abs() < 1e-9 && t.y_mps.abs() < 1e-9,
            "{t:?}"
        );
        assert!(t.yaw_radps.abs() < 1e-9, "{t:?}");
        // Three wheels: no twist.
        let mut three = state.clone();
        three.wheels.pop();
        assert!(executed_twist(&g, &three).is_none());
    }
}

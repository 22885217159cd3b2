//! [`Visualiser`]: the sink the simulator runner and the monitor feed; it writes to whatever
//! [`RecordingStream`] it is given and never knows whether that saves, spawns or streams.
//!
//! Two callers share one set of drawing primitives ([`Visualiser::log_base_pose`],
//! [`Visualiser::log_wheels`], [`Visualiser::log_icr`], [`Visualiser::log_arm`],
//! [`Visualiser::log_force`], [`Visualiser::log_twist`], [`Visualiser::observe_steering`],
//! [`Visualiser::observe_contact`], ...): [`Visualiser::log_snapshot`] for the built-in
//! runner's snapshots, and `crate::monitor` for messages received over Zenoh.

use std::time::Duration;

use handguide_control::guidance::Twist2;
use handguide_control::kinematics::ArmModel;
use handguide_control::steering::{Pose2, SteeringState};
use handguide_protocol::robot::{ArmSide, RobotDescription};
use handguide_sim::runner::{RunSummary, Snapshot};
use handguide_sim::world::{Clearance, World};
use nalgebra::{Vector2, Vector3};
use re_sdk::RecordingStream;
use re_sdk_types::archetypes::{
    Arrows3D, Boxes3D, Clear, LineStrips3D, Points3D, Scalars, SeriesLines, TextDocument, TextLog,
    Transform3D, ViewCoordinates,
};
use re_sdk_types::components::Color;
use re_sdk_types::components::{FillMode, TextLogLevel};
use re_sdk_types::datatypes::{Angle, RotationAxisAngle};

use super::geometry::{
    door_opening, f32x3, icr_in_base, region_outline, steering_state_code, steering_state_name, v3,
    world_from_base_vector,
};
use super::{VizError, paths, style};

/// Options of the [`Visualiser`]; [`VizConfig::default`] suits a full doorway run.
#[derive(Debug, Clone, PartialEq)]
pub struct VizConfig {
    /// Rate (of simulated time) at which snapshots are logged; events are detected at every
    /// snapshot regardless. 50 Hz keeps a 3-minute doorway run to a few MB.
    pub snapshot_rate_hz: f64,
    /// Length of force arrows per newton.
    pub force_scale_m_per_n: f64,
    /// Length of twist arrows per m/s.
    pub twist_scale_s: f64,
    /// Length of wheel drive arrows per m/s.
    pub drive_scale_s: f64,
    /// An ICR farther than this from the base centre is not drawn (near-straight motion).
    pub icr_max_distance_m: f64,
    /// A trail point is added once the base centre has moved this far.
    pub trail_spacing_m: f64,
    /// The trail is re-logged at most this often (it is one growing polyline).
    pub trail_period_s: f64,
}

impl Default for VizConfig {
    fn default() -> Self {
        VizConfig {
            snapshot_rate_hz: 50.0,
            force_scale_m_per_n: 0.025,
            twist_scale_s: 1.0,
            drive_scale_s: 0.5,
            icr_max_distance_m: 5.0,
            trail_spacing_m: 0.05,
            trail_period_s: 1.0,
        }
    }
}

impl VizConfig {
    /// Refuses non-finite or non-positive rates, scales and distances.
    pub fn validate(&self) -> Result<(), VizError> {
        let checks = [
            ("snapshot_rate_hz", self.snapshot_rate_hz),
            ("force_scale_m_per_n", self.force_scale_m_per_n),
            ("twist_scale_s", self.twist_scale_s),
            ("drive_scale_s", self.drive_scale_s),
            ("icr_max_distance_m", self.icr_max_distance_m),
            ("trail_spacing_m", self.trail_spacing_m),
            ("trail_period_s", self.trail_period_s),
        ];
        for (field, v) in checks {
            if !(v.is_finite() && v > 0.0) {
                return Err(VizError::Config(format!(
                    "`{field}` must be finite and > 0, got {v}"
                )));
            }
        }
        Ok(())
    }

    /// The logging period of [`VizConfig::snapshot_rate_hz`], ns (at least 1).
    pub fn snapshot_period_ns(&self) -> u64 {
        ((1e9 / self.snapshot_rate_hz).round() as u64).max(1)
    }
}

/// Decides which samples of a stream get logged: the first, then one per period on the grid
/// of the first logged time, skipping missed slots (a late sample takes the slot it falls in).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decimator {
    period_ns: u64,
    next_ns: Option<u64>,
}

impl Decimator {
    /// One sample per `period_ns` (at least 1 ns).
    pub fn new(period_ns: u64) -> Self {
        Decimator {
            period_ns: period_ns.max(1),
            next_ns: None,
        }
    }

    /// Whether a sample at `t_ns` is to be logged (and, if so, takes its slot). A sample
    /// earlier than the next slot (also one going back in time) is not.
    ///
    /// ```
    /// use handguide::viz::Decimator;
    /// let mut d = Decimator::new(10);
    /// let kept: Vec<u64> = [0, 3, 10, 12, 35, 39, 40].into_iter().filter(|t| d.due(*t)).collect();
    /// assert_eq!(kept, [0, 10, 35, 40]);
    /// ```
    pub fn due(&mut self, t_ns: u64) -> bool {
        if self.next_ns.is_some_and(|next| t_ns < next) {
            return false;
        }
        let next = self.next_ns.unwrap_or(t_ns);
        let missed = (t_ns - next) / self.period_ns;
        self.next_ns = Some(next + (missed + 1) * self.period_ns);
        true
    }
}

/// One wheel as the visualiser draws it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelSample {
    /// Contact point in `{B}`, m.
    pub contact_in_base_m: Vector2<f64>,
    /// Measured steer angle, rad.
    pub steer_rad: f64,
    /// Measured drive speed at the contact point, m/s.
    pub drive_mps: f64,
    /// What the base commands, when known (the monitor; the runner's snapshot has no
    /// per-wheel command).
    pub command: Option<WheelCommand>,
}

/// A wheel command: steer angle and drive speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelCommand {
    /// Commanded steer angle, rad.
    pub steer_rad: f64,
    /// Commanded drive speed, m/s.
    pub drive_mps: f64,
}

/// Which force arrow [`Visualiser::log_force`] draws at a gripper.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ForceKind {
    /// The true applied force (simulator), red: `world/forces/<side>/applied`.
    Applied = 0,
    /// The estimate `f_H = f_A + f_S`, blue: `world/forces/<side>/estimated`.
    Estimated = 1,
    /// The component `f_A` along the shoulder-tilt-to-hand line: `world/forces/<side>/f_a`.
    FA = 2,
    /// The component `f_S` along the tilt axis: `world/forces/<side>/f_s`.
    FS = 3,
}

impl ForceKind {
    /// The last path chunk (`applied`, `estimated`, `f_a`, `f_s`).
    pub fn as_str(self) -> &'static str {
        match self {
            ForceKind::Applied => "applied",
            ForceKind::Estimated => "estimated",
            ForceKind::FA => "f_a",
            ForceKind::FS => "f_s",
        }
    }

    fn color(self) -> Color {
        match self {
            ForceKind::Applied => style::FORCE_APPLIED,
            ForceKind::Estimated => style::FORCE_ESTIMATED,
            ForceKind::FA => style::FORCE_F_A,
            ForceKind::FS => style::FORCE_F_S,
        }
    }

    fn radius_factor(self) -> f32 {
        match self {
            ForceKind::Applied => 1.0,
            ForceKind::Estimated => 0.7,
            ForceKind::FA | ForceKind::FS => 0.45,
        }
    }

    /// Whether the magnitude is plotted (applied and estimated).
    fn is_plotted(self) -> bool {
        matches!(self, ForceKind::Applied | ForceKind::Estimated)
    }
}

/// Severity of an [`Visualiser::log_event`] entry (rerun's text log levels).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventLevel {
    /// Routine (reorientation, run start and end).
    Info,
    /// Something to look at (collision onset, watchdog).
    Warn,
    /// A failure.
    Error,
    /// Safety stop (e-stop).
    Critical,
}

impl EventLevel {
    fn as_str(self) -> &'static str {
        match self {
            EventLevel::Info => TextLogLevel::INFO,
            EventLevel::Warn => TextLogLevel::WARN,
            EventLevel::Error => TextLogLevel::ERROR,
            EventLevel::Critical => TextLogLevel::CRITICAL,
        }
    }
}

struct ArmView {
    side: ArmSide,
    model: ArmModel,
}

struct WheelView {
    name: String,
    radius_m: f64,
}

/// What the event detector remembers between snapshots.
#[derive(Default)]
struct EventState {
    steering: Option<SteeringState>,
    reorientation_stops: Option<u64>,
    reorienting_since_s: Option<f64>,
    contact_since_s: Option<f64>,
}

/// A visualisation sink over a [`RecordingStream`]: [`Visualiser::log_world`] once, then
/// [`Visualiser::log_snapshot`] for every simulator step (it decimates), plus
/// [`Visualiser::log_scalar`] and the event helpers for anything else. The stream decides
/// where the data goes ([`super::open_sink`]).
pub struct Visualiser {
    rec: RecordingStream,
    config: VizConfig,
    robot: RobotDescription,
    world: World,
    arms: Vec<ArmView>,
    wheels: Vec<WheelView>,
    decimator: Decimator,
    logged_snapshots: u64,
    events: EventState,
    icr_shown: bool,
    forces_shown: [[bool; 2]; 4],
    trail: Vec<[f32; 3]>,
    trail_logged_len: usize,
    next_trail_ns: u64,
}

impl Visualiser {
    /// A visualiser of `robot` in `world` writing to `rec`, with [`VizConfig::default`].
    /// Fails when an arm description cannot be turned into a kinematic model.
    pub fn new(
        rec: RecordingStream,
        robot: &RobotDescription,
        world: &World,
    ) -> Result<Self, VizError> {
        let arms = ArmSide::BOTH
            .into_iter()
            .map(|side| {
                ArmModel::new(robot.arms.get(side), robot.gravity_mps2)
                    .map(|model| ArmView { side, model })
                    .map_err(|e| VizError::Config(format!("{side} arm model: {e}")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let wheels = robot
            .base
            .wheels
            .iter()
            .map(|w| WheelView {
                name: w.name.clone(),
                radius_m: w.radius_m,
            })
            .collect();
        let config = VizConfig::default();
        Ok(Visualiser {
            rec,
            decimator: Decimator::new(config.snapshot_period_ns()),
            config,
            robot: robot.clone(),
            world: world.clone(),
            arms,
            wheels,
            logged_snapshots: 0,
            events: EventState::default(),
            icr_shown: false,
            forces_shown: [[false; 2]; 4],
            trail: Vec::new(),
            trail_logged_len: 0,
            next_trail_ns: 0,
        })
    }

    /// The same visualiser with other options (validated).
    pub fn with_config(mut self, config: VizConfig) -> Result<Self, VizError> {
        config.validate()?;
        self.decimator = Decimator::new(config.snapshot_period_ns());
        self.config = config;
        Ok(self)
    }

    /// The options in use.
    pub fn config(&self) -> &VizConfig {
        &self.config
    }

    /// The stream it writes to.
    pub fn recording(&self) -> &RecordingStream {
        &self.rec
    }

    /// Snapshots actually logged so far (after decimation).
    pub fn logged_snapshots(&self) -> u64 {
        self.logged_snapshots
    }

    /// Sets the `sim_time` timeline for what is logged next from this thread.
    pub fn set_time_ns(&self, t_ns: u64) {
        self.rec
            .set_time(paths::SIM_TIME, Duration::from_nanos(t_ns));
    }

    /// Logs everything that does not change: view coordinates, walls, door, regions, paths,
    /// named poses, the robot's fixed geometry (footprint box, mast) and the styles of the
    /// time series (names and colours). Call once, before the first snapshot.
    pub fn log_world(&self) -> Result<(), VizError> {
        let rec = &self.rec;
        rec.log_static(paths::WORLD, &ViewCoordinates::RIGHT_HAND_Z_UP())?;

        let walls: Vec<([f64; 2], [f64; 2])> = self
            .world
            .walls
            .iter()
            .map(|w| {
                let s = &w.segment;
                ([s.a.x, s.a.y], [s.b.x, s.b.y])
            })
            .collect();
        // An open world has none; the monitor may draw them later from the truth.
        if !walls.is_empty() {
            self.log_walls(&walls)?;
        }

        if let Some((a, b)) = door_opening(&self.world, 3.0) {
            let width = (a - b).norm();
            rec.log_static(
                paths::DOOR,
                &LineStrips3D::new([[f32x3(a.x, a.y, 0.0), f32x3(b.x, b.y, 0.0)]])
                    .with_colors([style::DOOR])
                    .with_radii([style::THIN_RADIUS_M * 2.0])
                    .with_labels([format!("door {width:.2} m")]),
            )?;
        }

        for (name, region) in &self.world.regions {
            let outline: Vec<[f32; 3]> = region_outline(region, 48)
                .into_iter()
                .map(|[x, y]| f32x3(x, y, 0.0))
                .collect();
            rec.log_static(
                format!("{}/{name}", paths::REGIONS),
                &LineStrips3D::new([outline])
                    .with_colors([style::REGION])
                    .with_radii([style::THIN_RADIUS_M])
                    .with_labels([name.as_str()]),
            )?;
        }

        for (name, path) in &self.world.paths {
            let pts: Vec<[f32; 3]> = path.points().map(|p| f32x3(p.x, p.y, 0.0)).collect();
            rec.log_static(
                format!("{}/{name}", paths::PATHS),
                &LineStrips3D::new([pts])
                    .with_colors([style::PATH])
                    .with_radii([style::THIN_RADIUS_M]),
            )?;
        }

        if !self.world.poses.is_empty() {
            let (pts, labels): (Vec<[f32; 3]>, Vec<&str>) = self
                .world
                .poses
                .iter()
                .map(|(n, p)| (f32x3(p.x_m, p.y_m, 0.0), n.as_str()))
                .unzip();
            rec.log_static(
                paths::POSES,
                &Points3D::new(pts)
                    .with_labels(labels)
                    .with_colors([style::POSE])
                    .with_radii([0.03_f32]),
            )?;
        }

        self.log_robot_model()?;
        self.log_series_styles()
    }

    fn log_robot_model(&self) -> Result<(), VizError> {
        let rec = &self.rec;
        let f = &self.robot.base.footprint;
        let h = style::BASE_HEIGHT_M;
        let cx = (f.x_min_m + f.x_max_m) / 2.0;
        let cy = (f.y_min_m + f.y_max_m) / 2.0;
        rec.log_static(
            paths::BASE,
            &Boxes3D::from_centers_and_half_sizes(
                [f32x3(cx, cy, f64::from(h) / 2.0)],
                [f32x3(
                    (f.x_max_m - f.x_min_m) / 2.0,
                    (f.y_max_m - f.y_min_m) / 2.0,
                    f64::from(h) / 2.0,
                )],
            )
            .with_colors([style::BASE])
            .with_fill_mode(FillMode::TransparentFillMajorWireframe),
        )?;
        let outline = [
            f32x3(f.x_min_m, f.y_min_m, 0.005),
            f32x3(f.x_max_m, f.y_min_m, 0.005),
            f32x3(f.x_max_m, f.y_max_m, 0.005),
            f32x3(f.x_min_m, f.y_max_m, 0.005),
            f32x3(f.x_min_m, f.y_min_m, 0.005),
        ];
        rec.log_static(
            paths::BASE_OUTLINE,
            &LineStrips3D::new([outline])
                .with_colors([style::BASE])
                .with_radii([style::THIN_RADIUS_M]),
        )?;
        // Mast from the base top to the shoulder bar joining the two arm mounts.
        let shoulders: Vec<Vector3<f64>> = self
            .arms
            .iter()
            .map(|a| a.model.base_from_arm0().translation.vector)
            .collect();
        if let [l, r] = shoulders.as_slice() {
            let mid = (l + r) / 2.0;
            rec.log_static(
                paths::BODY,
                &LineStrips3D::new([
                    vec![f32x3(mid.x, mid.y, f64::from(h)), v3(&mid)],
                    vec![v3(l), v3(r)],
                ])
                .with_colors([style::BODY])
                .with_radii([style::ARM_RADIUS_M * 1.4]),
            )?;
        }
        Ok(())
    }

    fn log_series_styles(&self) -> Result<(), VizError> {
        self.log_force_series_styles()?;
        self.log_twist_series_styles(&paths::TWIST_SOURCES)?;
        for (path, name) in [
            (
                paths::PLOT_STEERING_STATE,
                "steering state (0 drive … 4 e-stop)",
            ),
            (paths::PLOT_REORIENTATION_STOPS, "reorientation stops"),
            (paths::PLOT_CLEARANCE_FOOTPRINT, "chassis clearance (m)"),
            (paths::PLOT_CLEARANCE_ROBOT, "clearance with arms (m)"),
            (paths::PLOT_OPERATOR_PROGRESS, "operator progress"),
        ] {
            self.log_series_style(path, name, style::SERIES)?;
        }
        Ok(())
    }

    /// The name and colour of the time series at `path` (static).
    pub fn log_series_style(&self, path: &str, name: &str, color: Color) -> Result<(), VizError> {
        self.rec.log_static(
            path,
            &SeriesLines::new().with_names([name]).with_colors([color]),
        )?;
        Ok(())
    }

    /// Names and colours of the force magnitude series (red applied, blue estimated).
    pub fn log_force_series_styles(&self) -> Result<(), VizError> {
        for side in ArmSide::BOTH {
            for kind in [ForceKind::Applied, ForceKind::Estimated] {
                self.log_series_style(
                    &paths::plot_force(side, kind.as_str()),
                    &format!("{side} {} |f| (N)", kind.as_str()),
                    kind.color(),
                )?;
            }
        }
        Ok(())
    }

    /// Names and colours of the velocity series of the twist `sources`.
    pub fn log_twist_series_styles(&self, sources: &[&str]) -> Result<(), VizError> {
        for axis in paths::TWIST_AXES {
            let unit = if axis == "yaw" { "rad/s" } else { "m/s" };
            for source in sources {
                self.log_series_style(
                    &paths::plot_velocity(axis, source),
                    &format!("{axis} {source} ({unit})"),
                    style::twist(source),
                )?;
            }
        }
        Ok(())
    }

    /// Logs one simulator step. Events (steering transitions, collision onsets) are detected
    /// at every call; the scene and the time series only at [`VizConfig::snapshot_rate_hz`]
    /// of simulated time. Built from the same primitives the monitor uses
    /// ([`Visualiser::log_base_pose`], [`Visualiser::log_wheels`], ...).
    pub fn log_snapshot(&mut self, s: &Snapshot) -> Result<(), VizError> {
        self.set_time_ns(s.t_ns);
        self.observe_steering(s.t_s, s.steering_state, s.reorientation_stops)?;
        let contact = s.robot_clearance.is_collision();
        let onset = || {
            let part = if s.footprint_clearance.is_collision() {
                "chassis"
            } else {
                "arm"
            };
            format!(
                "collision onset: {part} touches wall `{}` at ({:.2}, {:.2}) m",
                self.wall_name(&s.robot_clearance),
                s.robot_clearance.wall_point.x,
                s.robot_clearance.wall_point.y
            )
        };
        let onset_text = (contact && self.events.contact_since_s.is_none()).then(onset);
        self.observe_contact(s.t_s, contact, onset_text)?;
        if !self.decimator.due(s.t_ns) {
            return Ok(());
        }
        self.logged_snapshots += 1;

        self.log_base_pose(s.t_ns, &s.pose)?;
        self.log_clearance(&s.robot_clearance)?;
        let wheels: Vec<WheelSample> = s
            .wheels
            .iter()
            .map(|w| WheelSample {
                contact_in_base_m: w.contact_in_base_m,
                steer_rad: w.steer_rad,
                drive_mps: w.drive_mps,
                command: None,
            })
            .collect();
        self.log_wheels(&wheels)?;
        let contacts: Vec<Vector2<f64>> = wheels.iter().map(|w| w.contact_in_base_m).collect();
        self.log_icr(&s.twist_cmd, &contacts)?;
        for side in ArmSide::BOTH {
            let i = side as usize;
            self.log_arm(side, s.q_rad[i])?;
            let at = s.gripper_world_m[i];
            self.log_force(ForceKind::Applied, side, &at, s.force_world_n[i])?;
            let est = world_from_base_vector(&s.pose, &s.estimated_force_base_n[i]);
            self.log_force(ForceKind::Estimated, side, &at, Some(est))?;
        }
        for (source, tw) in [
            ("requested", &s.twist_requested),
            ("executed", &s.twist_cmd),
            ("actual", &s.body_twist),
        ] {
            self.log_twist(source, tw)?;
        }
        self.log_steering_series(s.steering_state, s.reorientation_stops)?;
        self.log_scalar(
            paths::PLOT_CLEARANCE_FOOTPRINT,
            s.footprint_clearance.distance_m,
        )?;
        self.log_scalar(paths::PLOT_CLEARANCE_ROBOT, s.robot_clearance.distance_m)?;
        self.log_scalar(paths::PLOT_OPERATOR_PROGRESS, s.operator_progress)
    }

    /// The base pose `world ← {B}` at [`paths::ROBOT`], and the trail of the base centre at
    /// [`paths::TRAIL`] (a point every [`VizConfig::trail_spacing_m`], re-logged at most every
    /// [`VizConfig::trail_period_s`] of `t_ns`, the caller's time base).
    pub fn log_base_pose(&mut self, t_ns: u64, p: &Pose2) -> Result<(), VizError> {
        if !(p.x_m.is_finite() && p.y_m.is_finite() && p.yaw_rad.is_finite()) {
            return Ok(());
        }
        self.rec.log(
            paths::ROBOT,
            &Transform3D::from_translation_rotation(
                f32x3(p.x_m, p.y_m, 0.0),
                RotationAxisAngle::new([0.0_f32, 0.0, 1.0], Angle::from_radians(p.yaw_rad as f32)),
            ),
        )?;
        self.log_trail(t_ns, p)
    }

    /// The line from the robot's nearest point to the nearest wall, labelled with the
    /// distance (red when touching).
    pub fn log_clearance(&self, c: &Clearance) -> Result<(), VizError> {
        if c.distance_m.is_finite() {
            self.rec.log(
                paths::CLEARANCE,
                &LineStrips3D::new([[
                    f32x3(c.robot_point.x, c.robot_point.y, 0.01),
                    f32x3(c.wall_point.x, c.wall_point.y, 0.01),
                ]])
                .with_colors([if c.is_collision() {
                    style::FORCE_APPLIED
                } else {
                    style::DOOR
                }])
                .with_radii([style::THIN_RADIUS_M])
                .with_labels([format!("{:.3} m", c.distance_m)]),
            )?;
        }
        Ok(())
    }

    /// Each wheel (in description order): contact point, heading line, drive arrow and, when
    /// known, the commanded drive arrow along the commanded steer angle.
    pub fn log_wheels(&self, wheels: &[WheelSample]) -> Result<(), VizError> {
        let k = self.config.drive_scale_s;
        for (view, w) in self.wheels.iter().zip(wheels) {
            let c = w.contact_in_base_m;
            let (sn, cs) = w.steer_rad.sin_cos();
            let r = view.radius_m;
            self.rec.log(
                paths::wheel(&view.name),
                &Points3D::new([f32x3(c.x, c.y, 0.0)])
                    .with_colors([style::WHEEL])
                    .with_radii([0.02_f32]),
            )?;
            self.rec.log(
                paths::wheel_heading(&view.name),
                &LineStrips3D::new([[
                    f32x3(c.x - r * cs, c.y - r * sn, r),
                    f32x3(c.x + r * cs, c.y + r * sn, r),
                ]])
                .with_colors([style::WHEEL])
                .with_radii([0.02_f32]),
            )?;
            let u = w.drive_mps * k;
            self.rec.log(
                paths::wheel_drive(&view.name),
                &Arrows3D::from_vectors([f32x3(u * cs, u * sn, 0.0)])
                    .with_origins([f32x3(c.x, c.y, 0.01)])
                    .with_colors([style::WHEEL_DRIVE])
                    .with_radii([style::ARROW_RADIUS_M]),
            )?;
            if let Some(cmd) = &w.command {
                let (sn, cs) = cmd.steer_rad.sin_cos();
                let u = cmd.drive_mps * k;
                self.rec.log(
                    paths::wheel_drive_cmd(&view.name),
                    &Arrows3D::from_vectors([f32x3(u * cs, u * sn, 0.0)])
                        .with_origins([f32x3(c.x, c.y, 0.03)])
                        .with_colors([style::WHEEL_DRIVE_CMD])
                        .with_radii([style::ARROW_RADIUS_M * 0.6]),
                )?;
            }
        }
        Ok(())
    }

    /// The ICR of the executed twist with rays to the wheel contacts, or a clear when it is
    /// not defined (near-straight motion).
    pub fn log_icr(
        &mut self,
        executed: &Twist2,
        contacts: &[Vector2<f64>],
    ) -> Result<(), VizError> {
        match icr_in_base(executed, self.config.icr_max_distance_m) {
            Some(icr) => {
                let icr3 = f32x3(icr.x, icr.y, 0.01);
                self.rec.log(
                    paths::ICR,
                    &Points3D::new([icr3])
                        .with_colors([style::ICR])
                        .with_radii([0.04_f32])
                        .with_labels(["ICR"]),
                )?;
                let rays: Vec<[[f32; 3]; 2]> = contacts
                    .iter()
                    .map(|c| [icr3, f32x3(c.x, c.y, 0.01)])
                    .collect();
                self.rec.log(
                    paths::ICR_RAYS,
                    &LineStrips3D::new(rays)
                        .with_colors([style::ICR])
                        .with_radii([style::THIN_RADIUS_M / 2.0]),
                )?;
                self.icr_shown = true;
            }
            None if self.icr_shown => {
                self.rec.log(paths::ICR, &Clear::recursive())?;
                self.icr_shown = false;
            }
            None => {}
        }
        Ok(())
    }

    /// One arm's links from forward kinematics of `q_rad` and its gripper; returns the
    /// gripper position in `{B}`, or `None` (nothing logged, the last drawing stays) when the
    /// joint values do not fit the arm model (wrong count, non-finite).
    pub fn log_arm(&self, side: ArmSide, q_rad: &[f64]) -> Result<Option<Vector3<f64>>, VizError> {
        let Some(arm) = self.arms.iter().find(|a| a.side == side) else {
            return Ok(None);
        };
        let Ok(poses) = arm.model.forward(q_rad) else {
            return Ok(None);
        };
        let mut pts = vec![v3(&arm.model.base_from_arm0().translation.vector)];
        for i in 0..poses.dof() {
            push_distinct(&mut pts, v3(&poses.joint_origin_m(i)));
        }
        let hand = poses.hand_position_m();
        push_distinct(&mut pts, v3(&hand));
        self.rec.log(
            paths::arm_links(side),
            &LineStrips3D::new([pts])
                .with_colors([style::ARM])
                .with_radii([style::ARM_RADIUS_M]),
        )?;
        self.rec.log(
            paths::gripper(side),
            &Points3D::new([v3(&hand)])
                .with_colors([style::GRIPPER])
                .with_radii([style::GRIPPER_RADIUS_M]),
        )?;
        Ok(Some(hand))
    }

    /// A force arrow of `kind` at `at_world_m` (world frame, scaled by
    /// [`VizConfig::force_scale_m_per_n`]); `None` clears the arrow (a hand let go). For the
    /// applied and estimated forces the magnitude goes to `plots/force/<side>/<kind>` too
    /// (0 when `None`).
    pub fn log_force(
        &mut self,
        kind: ForceKind,
        side: ArmSide,
        at_world_m: &Vector3<f64>,
        force_world_n: Option<Vector3<f64>>,
    ) -> Result<(), VizError> {
        let path = paths::force(side, kind.as_str());
        let shown = &mut self.forces_shown[kind as usize][side as usize];
        match force_world_n.filter(|f| f.iter().all(|v| v.is_finite())) {
            Some(f) => {
                self.rec.log(
                    path,
                    &Arrows3D::from_vectors([v3(&(f * self.config.force_scale_m_per_n))])
                        .with_origins([v3(at_world_m)])
                        .with_colors([kind.color()])
                        .with_radii([style::ARROW_RADIUS_M * kind.radius_factor()]),
                )?;
                *shown = true;
            }
            None if *shown => {
                self.rec.log(path, &Clear::flat())?;
                *shown = false;
            }
            None => {}
        }
        if kind.is_plotted() {
            let magnitude = force_world_n.map_or(0.0, |f| f.norm());
            self.log_scalar(&paths::plot_force(side, kind.as_str()), magnitude)?;
        }
        Ok(())
    }

    /// A planar twist of `source` (`requested`, `executed`, `actual`, or a command source
    /// such as `guide`): an arrow at `world/robot/twist/<source>` and its three components at
    /// `plots/velocity/<axis>/<source>`.
    pub fn log_twist(&self, source: &str, tw: &Twist2) -> Result<(), VizError> {
        let k = self.config.twist_scale_s;
        if tw.x_mps.is_finite() && tw.y_mps.is_finite() {
            self.rec.log(
                paths::twist(source),
                &Arrows3D::from_vectors([f32x3(tw.x_mps * k, tw.y_mps * k, 0.0)])
                    .with_origins([[0.0, 0.0, style::TWIST_HEIGHT_M]])
                    .with_colors([style::twist(source)])
                    .with_radii([style::ARROW_RADIUS_M]),
            )?;
        }
        for (axis, v) in [("x", tw.x_mps), ("y", tw.y_mps), ("yaw", tw.yaw_radps)] {
            self.log_scalar(&paths::plot_velocity(axis, source), v)?;
        }
        Ok(())
    }

    /// The steering state and the reorientation stops as time series.
    pub fn log_steering_series(
        &self,
        state: SteeringState,
        reorientation_stops: u64,
    ) -> Result<(), VizError> {
        self.log_scalar(paths::PLOT_STEERING_STATE, steering_state_code(state))?;
        self.log_scalar(paths::PLOT_REORIENTATION_STOPS, reorientation_stops as f64)
    }

    fn log_trail(&mut self, t_ns: u64, p: &Pose2) -> Result<(), VizError> {
        let here = f32x3(p.x_m, p.y_m, 0.01);
        let far_enough = self.trail.last().is_none_or(|last| {
            let (dx, dy) = (here[0] - last[0], here[1] - last[1]);
            f64::from(dx.hypot(dy)) >= self.config.trail_spacing_m
        });
        if far_enough {
            self.trail.push(here);
        }
        if t_ns >= self.next_trail_ns && self.trail.len() != self.trail_logged_len {
            self.rec.log(
                paths::TRAIL,
                &LineStrips3D::new([self.trail.clone()])
                    .with_colors([style::TRAIL])
                    .with_radii([style::TRAIL_RADIUS_M]),
            )?;
            self.trail_logged_len = self.trail.len();
            self.next_trail_ns = t_ns + (self.config.trail_period_s * 1e9) as u64;
        }
        Ok(())
    }

    /// Steering events, detected at every call (`t_s`: the caller's time base, s): the
    /// state document at [`paths::STATUS_STEERING`] on change, reorientation start and end,
    /// e-stop latched and released.
    pub fn observe_steering(
        &mut self,
        t_s: f64,
        state: SteeringState,
        reorientation_stops: u64,
    ) -> Result<(), VizError> {
        let prev = self.events.steering.replace(state);
        if prev != Some(state) {
            self.rec.log(
                paths::STATUS_STEERING,
                &TextDocument::new(format!(
                    "steering: {}  (reorientation stops: {})",
                    steering_state_name(state),
                    reorientation_stops
                )),
            )?;
        }
        // A reorientation starts when the controller counts a stop to reorient while moving
        // (it then decelerates), or when it enters `Reorienting` from rest; it ends when the
        // wheels drive again or the base is at rest. A fast reorientation can pass through
        // `Reorienting` within one base-control step, so the stop counter is the main signal.
        let stops_before = self.events.reorientation_stops.replace(reorientation_stops);
        let new_stop = stops_before.is_some_and(|n| reorientation_stops > n);
        if self.events.reorienting_since_s.is_none() {
            let cause = if new_stop {
                Some(format!(
                    "stop #{} while moving, {}",
                    reorientation_stops,
                    steering_state_name(state)
                ))
            } else if state == SteeringState::Reorienting {
                Some(format!(
                    "from {}",
                    prev.map_or("start", steering_state_name)
                ))
            } else {
                None
            };
            if let Some(cause) = cause {
                self.events.reorienting_since_s = Some(t_s);
                self.log_event(EventLevel::Info, &format!("reorientation start ({cause})"))?;
            }
        } else if matches!(
            state,
            SteeringState::Driving | SteeringState::Stopped | SteeringState::EStopped
        ) && let Some(t0) = self.events.reorienting_since_s.take()
        {
            self.log_event(
                EventLevel::Info,
                &format!(
                    "reorientation end after {:.2} s, now {}",
                    t_s - t0,
                    steering_state_name(state)
                ),
            )?;
        }
        if let Some(prev) = prev.filter(|p| *p != state) {
            if state == SteeringState::EStopped {
                self.log_estop("steering controller latched the e-stop")?;
            } else if prev == SteeringState::EStopped {
                self.log_event(EventLevel::Warn, "e-stop released")?;
            }
        }
        Ok(())
    }

    /// Collision events (`t_s`: the caller's time base, s): `onset` (a description, given
    /// when `contact` starts) is logged as a warning; the end of a contact with its duration.
    pub fn observe_contact(
        &mut self,
        t_s: f64,
        contact: bool,
        onset: Option<String>,
    ) -> Result<(), VizError> {
        match (self.events.contact_since_s, contact) {
            (None, true) => {
                self.events.contact_since_s = Some(t_s);
                let text = onset.unwrap_or_else(|| "collision onset".to_owned());
                self.log_event(EventLevel::Warn, &text)?;
            }
            (Some(t0), false) => {
                self.events.contact_since_s = None;
                self.log_event(
                    EventLevel::Info,
                    &format!("contact ended after {:.2} s", t_s - t0),
                )?;
            }
            _ => {}
        }
        Ok(())
    }

    fn wall_name(&self, c: &Clearance) -> &str {
        c.wall
            .and_then(|i| self.world.walls.get(i))
            .map_or("?", |w| w.name.as_str())
    }

    /// Logs one value of a time series at `path` (under `plots/`, by convention) at the
    /// current time. Non-finite values (an infinite clearance in a world without walls) are
    /// skipped.
    pub fn log_scalar(&self, path: &str, value: f64) -> Result<(), VizError> {
        if value.is_finite() {
            self.rec.log(path, &Scalars::single(value))?;
        }
        Ok(())
    }

    /// Logs the CAN bus load (0..1) a node reports at `plots/can/bus_load/<node>`.
    pub fn log_can_bus_load(&self, node: &str, fraction: f64) -> Result<(), VizError> {
        self.log_scalar(&paths::plot_can_bus_load(node), fraction)
    }

    /// Logs the latency of one pipeline stage (ms) at `plots/latency/<stage>`.
    pub fn log_latency_ms(&self, stage: &str, ms: f64) -> Result<(), VizError> {
        self.log_scalar(&paths::plot_latency(stage), ms)
    }

    /// Logs a line to the `events` text log at the current time.
    pub fn log_event(&self, level: EventLevel, text: &str) -> Result<(), VizError> {
        self.rec.log(
            paths::EVENTS,
            &TextLog::new(text).with_level(level.as_str()),
        )?;
        Ok(())
    }

    /// Logs an e-stop (`CRITICAL`).
    pub fn log_estop(&self, reason: &str) -> Result<(), VizError> {
        self.log_event(EventLevel::Critical, &format!("e-stop: {reason}"))
    }

    /// Logs a command-watchdog stop (`WARN`): `what` says which node and how it is known
    /// (the monitor: from the node's `watchdog.trips` counter).
    pub fn log_watchdog(&self, what: &str) -> Result<(), VizError> {
        self.log_event(
            EventLevel::Warn,
            &format!("watchdog stop: {what}, base commanded zero"),
        )
    }

    /// Logs the end of a run: an `events` line and the summary as JSON at
    /// [`paths::SUMMARY`].
    pub fn log_summary(&self, summary: &RunSummary) -> Result<(), VizError> {
        let json = serde_json::to_string_pretty(summary)
            .map_err(|e| VizError::Config(format!("summary to JSON: {e}")))?;
        self.log_summary_text(
            &format!(
                "run end ({:?}): {:.1} s, {} reorientation stops, {} collisions, min clearance {:.3} m",
                summary.end_reason,
                summary.duration_s,
                summary.reorientation_stops,
                summary.collisions,
                summary.min_clearance_m
            ),
            &json,
        )
    }

    /// Logs `headline` to the `events` log and `json` (a run summary) at
    /// [`paths::SUMMARY`].
    pub fn log_summary_text(&self, headline: &str, json: &str) -> Result<(), VizError> {
        self.log_event(EventLevel::Info, headline)?;
        self.rec.log(
            paths::SUMMARY,
            &TextDocument::from_markdown(format!("```json\n{json}\n```")),
        )?;
        Ok(())
    }

    /// Logs the walls (segments `[x, y]` pairs in the world frame) at [`paths::WALLS`],
    /// static: what the monitor draws from the simulator's truth when it has no world.
    pub fn log_walls(&self, walls: &[([f64; 2], [f64; 2])]) -> Result<(), VizError> {
        let strips: Vec<[[f32; 3]; 2]> = walls
            .iter()
            .map(|(a, b)| [f32x3(a[0], a[1], 0.0), f32x3(b[0], b[1], 0.0)])
            .collect();
        self.rec.log_static(
            paths::WALLS,
            &LineStrips3D::new(strips)
                .with_colors([style::WALL])
                .with_radii([style::WALL_RADIUS_M]),
        )?;
        Ok(())
    }

    /// The world the visualiser was made with.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// Blocks until everything logged so far has reached the sink.
    pub fn flush(&self) -> Result<(), VizError> {
        self.rec
            .flush_blocking()
            .map_err(|e| VizError::Flush(e.to_string()))
    }
}

fn push_distinct(pts: &mut Vec<[f32; 3]>, p: [f32; 3]) {
    let same = pts.last().is_some_and(|q| {
        let d: f32 = q.iter().zip(&p).map(|(a, b)| (a - b).powi(2)).sum();
        d < 1e-6
    });
    if !same {
        pts.push(p);
    }
}

//! The paper's user study in simulation (docs/STUDY.md): simulated participants × trials ×
//! conditions × worlds, each trial one run of the [`Runner`] through the node cores, in
//! parallel over the machine's cores, deterministic for a seed whatever the number of
//! threads.
//!
//! - A [`Condition`] is the paper's (`paper`: its estimator, Table II's gains, the linear law,
//!   the ICR zone, no minimum turning radius, no spin gesture, the full moment of a one-handed
//!   pull, no slowing for the steering),
//!   its reference (`gamepad`), or the project's defaults (`improved`), each optionally with
//!   single [`Feature`]s switched on (`+name`) or off (`-name`): `paper+exact`,
//!   `improved-admittance`.
//! - A [`StudyWorld`] is a world (built-in or file) with a `start` pose, a `guide` path from
//!   it and a `goal` region; the trial is complete once the operator is at the end of the
//!   path with the robot in `return_goal` after `goal` when the world has one, in `goal`
//!   otherwise.
//! - A [`Participant`] is drawn from the study seed: a guide ([`GuideParams::sample`]) and a
//!   gamepad operator ([`GamepadParams::sample`]) with one or two hands. Every participant
//!   does every condition on every world, with the same seeds per trial (a paired design,
//!   like the paper's within-subject one).
//!
//! Pure: no files, no threads of its own beyond the rayon pool [`run_study`] is given; the
//! CLI (`handguide-sim study`) writes the CSV, JSON and report ([`report`]).

pub mod report;
mod stats;
pub mod svg;

use std::fmt;
use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

use crate::people::{GamepadParams, GuideParams, Hold};
use crate::runner::Runner;
use crate::scenario::{
    EndConditions, EstimatorModeSpec, GuidanceOptions, MappingSpec, Operator, OperatorSpec, Rates,
    Scenario, ScenarioError, ScenarioFile, SteeringOptions, builtin_world,
};
use crate::summary::{RunError, RunSummary};
use crate::world::World;

pub use stats::{Aggregate, Distribution};

/// Something wrong with a study's specification or one of its trials.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// A condition word that is not one.
    #[error(
        "condition `{given}`: {reason} (a condition is `paper`, `gamepad` or `improved`, then \
         `+feature` or `-feature` with features {features})"
    )]
    Condition {
        /// As given.
        given: String,
        /// What is wrong.
        reason: String,
        /// The known features.
        features: String,
    },
    /// A world that cannot be loaded or lacks what a study needs.
    #[error("world `{name}`: {reason}")]
    World {
        /// As given.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// A count or duration out of range.
    #[error("study: `{field}` {reason}")]
    Invalid {
        /// The field.
        field: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A trial's scenario did not validate.
    #[error("trial {trial}: {source}")]
    Scenario {
        /// The trial's label.
        trial: String,
        /// Why.
        source: ScenarioError,
    },
    /// A trial could not run.
    #[error("trial {trial}: {source}")]
    Run {
        /// The trial's label.
        trial: String,
        /// Why.
        source: RunError,
    },
}

/// One improvement of the project over the paper, switchable alone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Feature {
    /// The exact (least-squares) force estimator instead of the paper's virtual spring.
    Exact,
    /// The project's default gains instead of Table II's.
    Gains,
    /// The admittance (mass-damper) mapping instead of the linear law.
    Admittance,
    /// The 0.35 m minimum turning radius (paper section VI's suggestion).
    MinRadius,
    /// On-the-spot rotation with a raised arm (section VI's suggestion).
    Spin,
    /// One-handed guiding: a pull on one gripper turns the robot by its lateral component.
    OneHand,
    /// The base slows the body twist until the wheels' steering arrives.
    SlowSteer,
    /// The base compensates the drive speed of an offset wheel for its steer rate.
    SteerComp,
    /// Not a controller feature but what the participants were shown: where the path
    /// doubles back they turn the robot on the spot with the spin gesture
    /// (`GuideParams::spin_above_rad`, [`GuideParams::SHOWN_SPIN_ABOVE_RAD`]) instead of
    /// walking it round the turn. Off in `improved` (the committed study was run without
    /// it); `improved+spin_turns` measures it.
    SpinTurns,
    /// Like [`Feature::SpinTurns`], what the participants choose: where the path doubles
    /// back they turn the robot with a three-point turn (`GuideParams::three_point_above_rad`
    /// at [`GuideParams::THREE_POINT_ABOVE_RAD`]: the U-turn's end and the doorway's loop),
    /// forward and backward, as the paper's did (Fig. 6(b)). Off in every base condition;
    /// not with `spin_turns`.
    ThreePointTurns,
}

impl Feature {
    /// Every feature, in the order conditions print them.
    pub const ALL: [Feature; 10] = [
        Feature::Exact,
        Feature::Gains,
        Feature::Admittance,
        Feature::MinRadius,
        Feature::Spin,
        Feature::OneHand,
        Feature::SlowSteer,
        Feature::SteerComp,
        Feature::SpinTurns,
        Feature::ThreePointTurns,
    ];

    /// The word in a condition (`min_radius`).
    pub fn word(self) -> &'static str {
        match self {
            Feature::Exact => "exact",
            Feature::Gains => "gains",
            Feature::Admittance => "admittance",
            Feature::MinRadius => "min_radius",
            Feature::Spin => "spin",
            Feature::OneHand => "one_hand",
            Feature::SlowSteer => "slow_steer",
            Feature::SteerComp => "steer_comp",
            Feature::SpinTurns => "spin_turns",
            Feature::ThreePointTurns => "three_point_turns",
        }
    }

    fn from_word(word: &str) -> Option<Feature> {
        Feature::ALL.into_iter().find(|f| f.word() == word)
    }

    fn bit(self) -> u16 {
        1 << (self as u16)
    }
}

/// Who drives the robot in a condition.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Interface {
    /// Direct physical interaction: the guide pulls the grippers.
    Dpi,
    /// The F710 gamepad through the teleop node.
    Gamepad,
}

/// A set of [`Feature`]s.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Features(u16);

impl Features {
    /// The project's defaults (`improved`): every feature but [`Feature::SteerComp`] (off by
    /// default in the base node too) and [`Feature::SpinTurns`].
    pub const IMPROVED: Features = Features(
        (1 << Feature::Exact as u16)
            | (1 << Feature::Gains as u16)
            | (1 << Feature::Admittance as u16)
            | (1 << Feature::MinRadius as u16)
            | (1 << Feature::Spin as u16)
            | (1 << Feature::OneHand as u16)
            | (1 << Feature::SlowSteer as u16),
    );
    /// The paper's: none.
    pub const PAPER: Features = Features(0);

    /// Whether `f` is on.
    pub fn has(self, f: Feature) -> bool {
        self.0 & f.bit() != 0
    }

    fn with(self, f: Feature, on: bool) -> Features {
        if on {
            Features(self.0 | f.bit())
        } else {
            Features(self.0 & !f.bit())
        }
    }
}

/// One condition of the study.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct Condition {
    /// As written (`paper+exact`).
    pub name: String,
    /// Guide or gamepad.
    pub interface: Interface,
    /// The controller features on.
    pub features: Features,
}

impl Condition {
    /// Parses `paper`, `gamepad`, `improved`, each followed by any `+feature` / `-feature`.
    pub fn parse(text: &str) -> Result<Condition, StudyError> {
        let err = |reason: String| StudyError::Condition {
            given: text.to_string(),
            reason,
            features: Feature::ALL.map(Feature::word).join(", "),
        };
        let cut = text.find(['+', '-']).unwrap_or(text.len());
        let (base, mut rest) = text.split_at(cut);
        let (interface, mut features) = match base {
            "paper" => (Interface::Dpi, Features::PAPER),
            "improved" => (Interface::Dpi, Features::IMPROVED),
            "gamepad" => (Interface::Gamepad, Features::PAPER),
            "" => return Err(err("no base condition".into())),
            other => return Err(err(format!("unknown base condition `{other}`"))),
        };
        while let Some(sign) = rest.chars().next() {
            let on = sign == '+';
            let body = &rest[1..];
            let end = body.find(['+', '-']).unwrap_or(body.len());
            let word = &body[..end];
            let f =
                Feature::from_word(word).ok_or_else(|| err(format!("unknown feature `{word}`")))?;
            if features.has(f) == on {
                return Err(err(format!(
                    "`{sign}{word}` changes nothing: `{base}` already has it {}",
                    if on { "on" } else { "off" }
                )));
            }
            features = features.with(f, on);
            rest = &body[end..];
        }
        if features.has(Feature::SpinTurns) && features.has(Feature::ThreePointTurns) {
            return Err(err(
                "`spin_turns` and `three_point_turns` together: a participant turns the robot \
                 at a hairpin one way"
                    .into(),
            ));
        }
        Ok(Condition {
            name: text.to_string(),
            interface,
            features,
        })
    }

    /// The controller settings of this condition as a scenario's fields: estimator mode,
    /// gain set, guidance and steering options. `admittance` is the robot's default
    /// admittance (used when the admittance is on over a gain set without one).
    fn settings(
        &self,
        admittance: Option<(f64, f64)>,
    ) -> (
        EstimatorModeSpec,
        Option<String>,
        GuidanceOptions,
        SteeringOptions,
    ) {
        let f = self.features;
        let estimator = if f.has(Feature::Exact) {
            EstimatorModeSpec::Exact
        } else {
            EstimatorModeSpec::Paper
        };
        let gain_set = (!f.has(Feature::Gains)).then(|| "paper".to_string());
        let (mapping, mass, inertia) = match (f.has(Feature::Admittance), admittance) {
            (true, Some((m, j))) => (MappingSpec::Admittance, Some(m), Some(j)),
            _ => (MappingSpec::Linear, None, None),
        };
        let guidance = GuidanceOptions {
            min_turning_radius: f.has(Feature::MinRadius),
            spin: f.has(Feature::Spin),
            icr_zone: true,
            one_hand: f.has(Feature::OneHand),
            mapping: Some(mapping),
            admittance_mass_kg: mass,
            admittance_yaw_inertia_kgm2: inertia,
            ..GuidanceOptions::default()
        };
        let steering = SteeringOptions {
            slow_until_aligned: f.has(Feature::SlowSteer),
            compensate_steer_rate: f.has(Feature::SteerComp),
        };
        (estimator, gain_set, guidance, steering)
    }
}

impl fmt::Display for Condition {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.name)
    }
}

/// A world of the study and its task.
#[derive(Debug, Clone)]
pub struct StudyWorld {
    /// The name it was given by (a built-in name or a file path).
    pub source: String,
    /// The world.
    pub world: World,
    /// When a trial is complete.
    pub end: EndConditions,
}

impl StudyWorld {
    /// A built-in world name or a world file path, checked for what a study needs.
    pub fn load(name_or_path: &str) -> Result<StudyWorld, StudyError> {
        let err = |reason: String| StudyError::World {
            name: name_or_path.to_string(),
            reason,
        };
        let world = match builtin_world(name_or_path) {
            Some(w) => w,
            None if Path::new(name_or_path).exists() => {
                World::load(name_or_path).map_err(|e| err(e.to_string()))?
            }
            None => {
                return Err(err(format!(
                    "neither a built-in world ({}) nor a file",
                    crate::scenario::BUILTIN_WORLDS.join(", ")
                )));
            }
        };
        for (what, ok) in [
            ("a `start` pose", world.pose("start").is_some()),
            ("a `guide` path", world.path("guide").is_some()),
            ("a `goal` region", world.region("goal").is_some()),
        ] {
            if !ok {
                return Err(err(format!(
                    "a study world needs {what} (docs/SCENARIOS.md, \"The study\")"
                )));
            }
        }
        let end = if world.region("return_goal").is_some() {
            EndConditions {
                operator_finished: true,
                in_region: Some("return_goal".into()),
                after_visiting: vec!["goal".into()],
            }
        } else {
            EndConditions {
                operator_finished: true,
                in_region: Some("goal".into()),
                after_visiting: Vec::new(),
            }
        };
        Ok(StudyWorld {
            source: name_or_path.to_string(),
            world,
            end,
        })
    }

    /// The world's name (from its file).
    pub fn name(&self) -> &str {
        &self.world.name
    }
}

/// How participants hold the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Hands {
    /// Everyone holds both grippers.
    Both,
    /// Each participant is drawn: both grippers (2 in 3), the left or the right one (1 in 6
    /// each), as the paper's participants used one hand or two.
    Mixed,
    /// Everyone holds the left gripper only.
    Left,
    /// Everyone holds the right gripper only.
    Right,
}

impl Hands {
    /// Parses `both`, `mixed`, `left`, `right`.
    pub fn parse(text: &str) -> Option<Hands> {
        match text {
            "both" => Some(Hands::Both),
            "mixed" => Some(Hands::Mixed),
            "left" => Some(Hands::Left),
            "right" => Some(Hands::Right),
            _ => None,
        }
    }
}

/// One simulated participant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Participant {
    /// 1-based number.
    pub number: u32,
    /// Its seed (the trials' seeds derive from it).
    pub seed: u64,
    /// How they guide.
    pub guide: GuideParams,
    /// How they drive the gamepad.
    pub gamepad: GamepadParams,
    /// Which gripper(s) they hold.
    pub hold: Hold,
}

impl Participant {
    /// Participant `number` (1-based) of a study seeded `study_seed`.
    pub fn draw(study_seed: u64, number: u32, hands: Hands) -> Participant {
        let seed = mix(study_seed, u64::from(number));
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5be0_cd19_137e_2179);
        let hold = match hands {
            Hands::Both => Hold::Both,
            Hands::Left => Hold::Left,
            Hands::Right => Hold::Right,
            Hands::Mixed => match rng.random_range(0..6u8) {
                0 => Hold::Left,
                1 => Hold::Right,
                _ => Hold::Both,
            },
        };
        Participant {
            number,
            seed,
            guide: GuideParams::sample(seed),
            gamepad: GamepadParams::sample(seed),
            hold,
        }
    }

    /// The seed of this participant's trial `trial` (1-based): the same in every condition
    /// and world.
    pub fn trial_seed(&self, trial: u32) -> u64 {
        mix(self.seed, u64::from(trial))
    }
}

/// SplitMix64 of `a` and `b`: independent seeds from a study seed and an index.
fn mix(a: u64, b: u64) -> u64 {
    let mut z = a ^ b.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// What to run.
#[derive(Debug, Clone)]
pub struct StudySpec {
    /// The worlds.
    pub worlds: Vec<StudyWorld>,
    /// The conditions.
    pub conditions: Vec<Condition>,
    /// Participants (each does every trial of every condition on every world).
    pub participants: u32,
    /// Trials per participant, condition and world.
    pub trials: u32,
    /// Seed of the participants and their trials.
    pub seed: u64,
    /// How participants hold the robot.
    pub hands: Hands,
    /// The longest a trial may last before it counts as not completed.
    pub time_limit_s: f64,
    /// Keep each trial's path (for the report's figures) at this period; 0: none.
    pub path_period_s: f64,
}

impl StudySpec {
    /// The paper's conditions.
    pub const DEFAULT_CONDITIONS: [&str; 3] = ["paper", "gamepad", "improved"];
    /// The study's worlds: every world shipped in `sim/worlds/`
    /// ([`crate::world::SHIPPED_WORLDS`]).
    pub fn default_worlds() -> Vec<&'static str> {
        crate::world::SHIPPED_WORLDS
            .iter()
            .map(|(n, _)| *n)
            .collect()
    }

    /// Checks the counts.
    pub fn validate(&self) -> Result<(), StudyError> {
        let invalid = |field, reason: &str| {
            Err(StudyError::Invalid {
                field,
                reason: reason.to_string(),
            })
        };
        if self.worlds.is_empty() {
            return invalid("worlds", "is empty");
        }
        if self.conditions.is_empty() {
            return invalid("conditions", "is empty");
        }
        if !(1..=1000).contains(&self.participants) {
            return invalid("participants", "must be 1..=1000");
        }
        if !(1..=100).contains(&self.trials) {
            return invalid("trials", "must be 1..=100");
        }
        if !(self.time_limit_s.is_finite()
            && self.time_limit_s > 0.0
            && self.time_limit_s <= 3600.0)
        {
            return invalid("time_limit_s", "must be in (0, 3600] s");
        }
        if !(self.path_period_s.is_finite() && self.path_period_s >= 0.0) {
            return invalid("path_period_s", "must be finite and >= 0");
        }
        Ok(())
    }

    /// The participants.
    pub fn draw_participants(&self) -> Vec<Participant> {
        (1..=self.participants)
            .map(|n| Participant::draw(self.seed, n, self.hands))
            .collect()
    }

    /// Number of trials in all.
    pub fn trial_count(&self) -> usize {
        self.worlds.len()
            * self.conditions.len()
            * self.participants as usize
            * self.trials as usize
    }
}

/// One trial's identity and result.
#[derive(Debug, Clone, Serialize)]
pub struct TrialResult {
    /// World name.
    pub world: String,
    /// Condition name.
    pub condition: String,
    /// Participant number (1-based).
    pub participant: u32,
    /// Trial number (1-based).
    pub trial: u32,
    /// `both`, `left`, `right` (the gamepad's operator holds none; shown as `-`).
    pub hands: String,
    /// The run's seed.
    pub seed: u64,
    /// The run's metrics.
    pub summary: RunSummary,
    /// The base centre's path, `[x, y]` every `path_period_s` (not in the CSV).
    #[serde(skip)]
    pub path_m: Vec<[f32; 2]>,
}

impl TrialResult {
    /// The CSV header of [`TrialResult::csv_row`].
    pub const CSV_HEADER: &'static str = "world,condition,participant,trial,hands,seed,completed,\
end_reason,time_s,reorientation_stops,reorientation_time_s,collisions,chassis_collisions,\
contact_time_s,min_clearance_m,min_clearance_with_arms_m,mean_pull_n,peak_pull_n,\
mean_pull_left_n,peak_pull_left_n,mean_pull_right_n,peak_pull_right_n,path_length_m,\
mean_speed_mps,on_spot_turn_rad,jerk_rms_mps3,yaw_jerk_rms_radps3";

    /// One CSV row (fixed precision, so the same run writes the same bytes).
    pub fn csv_row(&self) -> String {
        let s = &self.summary;
        format!(
            "{},{},{},{},{},{},{},{:?},{:.3},{},{:.3},{},{},{:.3},{:.4},{:.4},{:.2},{:.2},{:.2},\
             {:.2},{:.2},{:.2},{:.3},{:.4},{:.3},{:.3},{:.3}",
            self.world,
            self.condition,
            self.participant,
            self.trial,
            self.hands,
            self.seed,
            s.completed,
            s.end_reason,
            s.duration_s,
            s.reorientation_stops,
            s.reorientation_time_s,
            s.collisions,
            s.footprint_collisions,
            s.time_in_collision_s,
            finite_or(s.min_clearance_m, -1.0),
            finite_or(s.min_clearance_with_arms_m, -1.0),
            s.mean_force_n,
            s.peak_force_n,
            s.mean_gripper_force_n[0],
            s.peak_gripper_force_n[0],
            s.mean_gripper_force_n[1],
            s.peak_gripper_force_n[1],
            s.path_length_m,
            s.mean_speed_mps,
            s.on_spot_turn_rad,
            s.jerk_rms_mps3,
            s.yaw_jerk_rms_radps3,
        )
    }
}

fn finite_or(v: f64, or: f64) -> f64 {
    if v.is_finite() { v } else { or }
}

/// Everything a study produced.
#[derive(Debug, Clone, Serialize)]
pub struct StudyResults {
    /// The seed.
    pub seed: u64,
    /// Participants per condition and world.
    pub participants: Vec<Participant>,
    /// Trials per participant, condition and world.
    pub trials: u32,
    /// World names, in the spec's order.
    pub worlds: Vec<String>,
    /// Condition names, in the spec's order.
    pub conditions: Vec<String>,
    /// Every trial: world-major, then condition, participant, trial.
    pub results: Vec<TrialResult>,
}

impl StudyResults {
    /// The trials as CSV (header and one row per trial).
    pub fn to_csv(&self) -> String {
        let mut out = String::from(TrialResult::CSV_HEADER);
        out.push('\n');
        for r in &self.results {
            out.push_str(&r.csv_row());
            out.push('\n');
        }
        out
    }

    /// The trials of one world and condition.
    pub fn cell<'a>(
        &'a self,
        world: &'a str,
        condition: &'a str,
    ) -> impl Iterator<Item = &'a TrialResult> + 'a {
        self.results
            .iter()
            .filter(move |r| r.world == world && r.condition == condition)
    }

    /// The aggregate of one world and condition.
    pub fn aggregate(&self, world: &str, condition: &str) -> Aggregate {
        Aggregate::of(self.cell(world, condition).map(|r| &r.summary))
    }
}

/// One trial to run.
#[derive(Debug, Clone, Copy)]
struct TrialSpec {
    world: usize,
    condition: usize,
    participant: usize,
    trial: u32,
}

/// The scenario of one trial: the world's task, the condition's controllers, the
/// participant's operator with the trial's seed.
pub fn trial_scenario(
    world: &StudyWorld,
    condition: &Condition,
    participant: &Participant,
    trial: u32,
    time_limit_s: f64,
) -> Result<Scenario, StudyError> {
    let label = format!(
        "{} {} p{} t{}",
        world.name(),
        condition.name,
        participant.number,
        trial
    );
    let robot = handguide_protocol::robot::RobotDescription::irl1();
    let admittance = robot
        .guidance
        .admittance
        .map(|a| (a.mass_kg, a.yaw_inertia_kgm2));
    let (estimator_mode, gain_set, guidance, steering) = condition.settings(admittance);
    let operator = match condition.interface {
        Interface::Dpi => OperatorSpec::Guide {
            hold: participant.hold,
            path: "guide".into(),
            sample_params: false,
            params: toml::Table::new(),
        },
        Interface::Gamepad => OperatorSpec::Gamepad {
            path: "guide".into(),
            sample_params: false,
            params: toml::Table::new(),
        },
    };
    let file = ScenarioFile {
        name: label.clone(),
        description: String::new(),
        seed: participant.trial_seed(trial),
        world: world.source.clone(),
        robot: "irl1".into(),
        start_pose: "start".into(),
        duration_s: time_limit_s,
        end: world.end.clone(),
        rates: Rates::default(),
        estimator_mode,
        gain_set,
        guidance,
        steering,
        arm_home_rad: None,
        operator,
        faults: Vec::new(),
    };
    let mut scenario = Scenario::from_file(file, None).map_err(|source| StudyError::Scenario {
        trial: label.clone(),
        source,
    })?;
    scenario.operator = match scenario.operator {
        Operator::Guide { hold, path, .. } => Operator::Guide {
            hold,
            path,
            // A participant shown how to turn on the spot uses the spin gesture where the
            // path doubles back.
            params: GuideParams {
                spin_above_rad: if condition.features.has(Feature::SpinTurns) {
                    GuideParams::SHOWN_SPIN_ABOVE_RAD
                } else {
                    0.0
                },
                // One who chooses a three-point turn there.
                three_point_above_rad: if condition.features.has(Feature::ThreePointTurns) {
                    GuideParams::THREE_POINT_ABOVE_RAD
                } else {
                    0.0
                },
                ..participant.guide
            },
        },
        Operator::Gamepad { path, .. } => Operator::Gamepad {
            path,
            params: participant.gamepad,
        },
        other => other,
    };
    Ok(scenario)
}

/// Runs every trial of `spec` on the current rayon pool (install one to choose the number
/// of threads), calling `progress` after each (from any thread). The results are in the
/// spec's order and the same for a seed whatever the number of threads: each trial is
/// independent and seeded by its participant and number.
pub fn run_study(
    spec: &StudySpec,
    progress: &(dyn Fn(&TrialResult) + Sync),
) -> Result<StudyResults, StudyError> {
    spec.validate()?;
    let participants = spec.draw_participants();
    let mut trials = Vec::with_capacity(spec.trial_count());
    for world in 0..spec.worlds.len() {
        for condition in 0..spec.conditions.len() {
            for participant in 0..participants.len() {
                for trial in 1..=spec.trials {
                    trials.push(TrialSpec {
                        world,
                        condition,
                        participant,
                        trial,
                    });
                }
            }
        }
    }
    // Build every scenario first: a bad world or condition fails before any trial runs.
    let scenarios = trials
        .iter()
        .map(|t| {
            trial_scenario(
                &spec.worlds[t.world],
                &spec.conditions[t.condition],
                &participants[t.participant],
                t.trial,
                spec.time_limit_s,
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    let results = trials
        .par_iter()
        .zip(scenarios.par_iter())
        .map(|(t, scenario)| {
            let r = run_trial(spec, &participants[t.participant], t, scenario)?;
            progress(&r);
            Ok(r)
        })
        .collect::<Result<Vec<_>, StudyError>>()?;
    Ok(StudyResults {
        seed: spec.seed,
        participants,
        trials: spec.trials,
        worlds: spec.worlds.iter().map(|w| w.name().to_string()).collect(),
        conditions: spec.conditions.iter().map(|c| c.name.clone()).collect(),
        results,
    })
}

fn run_trial(
    spec: &StudySpec,
    participant: &Participant,
    t: &TrialSpec,
    scenario: &Scenario,
) -> Result<TrialResult, StudyError> {
    let condition = &spec.conditions[t.condition];
    let mut runner = Runner::new(scenario).map_err(|source| StudyError::Run {
        trial: scenario.name().to_string(),
        source,
    })?;
    let every = ((spec.path_period_s / runner.dt_s()).round() as u64).max(1);
    let keep_path = spec.path_period_s > 0.0;
    let mut path_m = Vec::new();
    let summary = runner.run_with(&mut |s| {
        if keep_path && s.step % every == 0 {
            path_m.push([s.pose.x_m as f32, s.pose.y_m as f32]);
        }
    });
    Ok(TrialResult {
        world: spec.worlds[t.world].name().to_string(),
        condition: condition.name.clone(),
        participant: participant.number,
        trial: t.trial,
        hands: match condition.interface {
            Interface::Dpi => hold_word(participant.hold).to_string(),
            Interface::Gamepad => "-".to_string(),
        },
        seed: scenario.seed,
        summary,
        path_m,
    })
}

/// `both`, `left`, `right`.
pub fn hold_word(hold: Hold) -> &'static str {
    match hold {
        Hold::Both => "both",
        Hold::Left => "left",
        Hold::Right => "right",
    }
}

#[cfg(test)]
mod tests;

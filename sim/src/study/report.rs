//! The study's report: a markdown page with its figures (docs/STUDY.md is one).

use std::fmt::Write;

use serde::Serialize;

use super::stats::{Aggregate, Distribution};
use super::svg::{BoxEntry, box_plot, paths_plot};
use super::{StudyResults, StudyWorld};

/// The paper's Fig. 7 figures (15 participants × 5 trials of the doorway, section V):
/// completion time mean and standard deviation, s.
pub const PAPER_GAMEPAD_TIME_S: (f64, f64) = (39.7, 10.7);
/// The same for direct physical interaction.
pub const PAPER_DPI_TIME_S: (f64, f64) = (45.5, 19.1);

/// How a study was run (for the report's header; not part of the results).
#[derive(Debug, Clone)]
pub struct RunInfo {
    /// The command that regenerates the report.
    pub command: String,
    /// Rayon threads used.
    pub threads: usize,
    /// Wall time of the trials, s.
    pub wall_s: f64,
    /// The trials' simulated time, s.
    pub simulated_s: f64,
    /// How participants held the robot (`mixed`, `both`, ...).
    pub hands: String,
    /// The trials' time limit, s.
    pub time_limit_s: f64,
}

/// The project's goal for its own condition on one world (issue 12): every trial completed,
/// no collision, no slower than the gamepad on average, at least 80 % fewer reorientation
/// stops than the paper's condition.
#[derive(Debug, Clone, Serialize)]
pub struct Goal {
    /// World.
    pub world: String,
    /// Every trial completed.
    pub all_completed: bool,
    /// No collision in any trial.
    pub no_collision: bool,
    /// Mean completion time of the condition and of the gamepad (completed trials), s.
    pub time_s: (f64, f64),
    /// Mean stops per trial of the condition and of `paper`.
    pub stops: (f64, f64),
}

impl Goal {
    /// The goal of `condition` against `gamepad` and `paper` on `world`; `None` when one of
    /// them is not in the study.
    pub fn of(results: &StudyResults, world: &str, condition: &str) -> Option<Goal> {
        let has = |c: &str| results.conditions.iter().any(|x| x == c);
        if !(has(condition) && has("gamepad") && has("paper")) {
            return None;
        }
        let ours = results.aggregate(world, condition);
        let pad = results.aggregate(world, "gamepad");
        let paper = results.aggregate(world, "paper");
        Some(Goal {
            world: world.to_string(),
            all_completed: ours.completed == ours.trials,
            no_collision: ours.collisions == 0,
            time_s: (ours.time_s.mean, pad.time_s.mean),
            stops: (ours.stops.mean, paper.stops.mean),
        })
    }

    /// Not slower than the gamepad (a gamepad that never completed is beaten by any time).
    pub fn fast_enough(&self) -> bool {
        let (ours, pad) = self.time_s;
        ours.is_finite() && (!pad.is_finite() || ours <= pad)
    }

    /// At least 80 % fewer stops than the paper's condition (none when it had none).
    pub fn few_stops(&self) -> bool {
        let (ours, paper) = self.stops;
        ours <= 0.2 * paper
    }

    /// Every part met.
    pub fn met(&self) -> bool {
        self.all_completed && self.no_collision && self.fast_enough() && self.few_stops()
    }
}

/// The report: the markdown page and its figures, each `(file name, contents)`; the
/// markdown links the figures by `figures_dir`/name.
pub fn render(
    results: &StudyResults,
    worlds: &[StudyWorld],
    info: &RunInfo,
    figures_dir: &str,
) -> (String, Vec<(String, String)>) {
    let mut figures = Vec::new();
    let mut md = String::new();
    let trials = results.results.len();
    let _ = writeln!(
        md,
        "# The paper's study in simulation\n\n\
         <!-- Written by `{}`; regenerate it rather than editing it. -->\n\n\
         {} simulated participants × {} trials × {} conditions × {} worlds = {trials} trials, \
         seed {}, hands `{}`, time limit {:.0} s per trial. Every trial is one run of the node \
         cores the robot deploys (`handguide_sim::runner`: the arm, guide, teleop and base cores \
         over the simulated CAN bus and devices), so these are the controllers a person would \
         hold. Run with {} threads in {:.0} s of wall time for {:.0} s simulated ({:.0}× real \
         time).\n\n\
         Regenerate: `{}`",
        info.command,
        results.participants.len(),
        results.trials,
        results.conditions.len(),
        results.worlds.len(),
        results.seed,
        info.hands,
        info.time_limit_s,
        info.threads,
        info.wall_s,
        info.simulated_s,
        info.simulated_s / info.wall_s.max(1e-9),
        info.command,
    );
    let _ = writeln!(
        md,
        "\nThe conditions (docs/SCENARIOS.md, \"The study\"): `paper` is the published system \
         (its virtual-spring estimator, Table II's gains, the linear law, the ICR zone, no \
         minimum turning radius, no spin gesture, the full moment of a one-handed pull, no \
         slowing for the steering); `gamepad` its \
         reference, the same base driven with the F710; `improved` the project's defaults; a \
         `+feature` or `-feature` switches one improvement alone. The per-trial data are in \
         `{figures_dir}/trials.csv`, the aggregates in `{figures_dir}/summary.json`."
    );

    // The goal.
    let goals: Vec<Goal> = results
        .worlds
        .iter()
        .filter_map(|w| Goal::of(results, w, "improved"))
        .collect();
    if !goals.is_empty() {
        let met = goals.iter().filter(|g| g.met()).count();
        let _ = writeln!(
            md,
            "\n## The goal of the project's condition\n\n\
             `improved` completes every trial of every world with no collision, no slower than \
             the gamepad on average, with at least 80 % fewer reorientation stops than `paper`. \
             Met on **{met} of {}** worlds:\n\n\
             | world | completed | collisions | time: improved / gamepad (s) | stops per trial: improved / paper | met |\n\
             |---|---|---|---|---|---|",
            goals.len()
        );
        for g in &goals {
            let agg = results.aggregate(&g.world, "improved");
            let _ = writeln!(
                md,
                "| {} | {}/{}{} | {}{} | {} / {}{} | {:.2} / {:.2}{} | {} |",
                g.world,
                agg.completed,
                agg.trials,
                mark(g.all_completed),
                agg.collisions,
                mark(g.no_collision),
                num(g.time_s.0, 1),
                num(g.time_s.1, 1),
                mark(g.fast_enough()),
                g.stops.0,
                g.stops.1,
                mark(g.few_stops()),
                if g.met() { "yes" } else { "**no**" }
            );
        }
    }

    // Beside the paper.
    if let Some(doorway) = results.worlds.iter().find(|w| *w == "doorway") {
        let _ = writeln!(
            md,
            "\n## Beside the paper\n\n\
             The paper (section V, Fig. 7; 15 people, 5 trials each, the doorway): gamepad \
             {:.1} s (σ {:.1}), DPI {:.1} s (σ {:.1}); it found the gamepad faster on average, \
             that the DPI could not turn on the spot, and that its users stopped to reorient. \
             Here, the doorway (completed trials):\n\n\
             | condition | time mean (σ), s | stops per trial | turned on the spot per trial, rad |\n\
             |---|---|---|---|",
            PAPER_GAMEPAD_TIME_S.0, PAPER_GAMEPAD_TIME_S.1, PAPER_DPI_TIME_S.0, PAPER_DPI_TIME_S.1
        );
        for c in &results.conditions {
            let a = results.aggregate(doorway, c);
            let _ = writeln!(
                md,
                "| {c} | {} ({}) | {:.2} | {:.2} |",
                num(a.time_s.mean, 1),
                num(a.time_s.sd, 1),
                a.stops.mean,
                a.on_spot_turn_rad.mean
            );
        }
        let _ = writeln!(md, "\nOver every world:\n");
        for c in ["paper", "improved"] {
            if !results.conditions.iter().any(|x| x == c) {
                continue;
            }
            for w in &results.worlds {
                let a = results.aggregate(w, c);
                let g = results.aggregate(w, "gamepad");
                if g.trials == 0 {
                    continue;
                }
                let _ = writeln!(
                    md,
                    "- {w}, `{c}` against `gamepad`: time {} vs {} s; stops {:.2} vs {:.2}; \
                     on the spot {:.2} vs {:.2} rad.",
                    num(a.time_s.mean, 1),
                    num(g.time_s.mean, 1),
                    a.stops.mean,
                    g.stops.mean,
                    a.on_spot_turn_rad.mean,
                    g.on_spot_turn_rad.mean
                );
            }
        }
    }

    // Per world.
    let _ = writeln!(
        md,
        "\n## Results per world\n\n\
         Time over the completed trials; stops and pulls per trial (a pull is the larger \
         gripper force, averaged over the run, the peak its largest); collisions are onsets of \
         contact of the chassis (footprint and wheels at their steering angles) or the arms, \
         summed over the trials; clearance the smallest over them.\n\n\
         | world | condition | completed | time mean (σ), s | median | stops | stop time, s | collisions (trials) | contact, s | min clearance, m | mean pull, N | peak pull, N | yaw jerk, rad/s³ |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    let mut summary_json = Vec::new();
    for w in &results.worlds {
        for c in &results.conditions {
            let a = results.aggregate(w, c);
            let _ = writeln!(
                md,
                "| {w} | {c} | {}/{} | {} ({}) | {} | {:.2} | {:.2} | {} ({}) | {:.2} | {} | {:.1} | {:.1} | {:.1} |",
                a.completed,
                a.trials,
                num(a.time_s.mean, 1),
                num(a.time_s.sd, 1),
                num(a.time_s.median, 1),
                a.stops.mean,
                a.stop_time_s.mean,
                a.collisions,
                a.trials_with_collision,
                a.contact_time_s,
                num(a.min_clearance_m, 3),
                a.mean_pull_n.mean,
                a.peak_pull_n.max,
                a.yaw_jerk_rms_radps3.mean,
            );
            summary_json.push(CellJson {
                world: w.clone(),
                condition: c.clone(),
                aggregate: a,
            });
        }
    }
    figures.push((
        "summary.json".to_string(),
        serde_json::to_string_pretty(&summary_json).unwrap_or_default(),
    ));

    // Figures.
    let metric = |f: fn(&Aggregate) -> Distribution, with_paper: bool| {
        results
            .worlds
            .iter()
            .map(|w| {
                let mut entries: Vec<BoxEntry> = results
                    .conditions
                    .iter()
                    .map(|c| BoxEntry {
                        series: c.clone(),
                        dist: f(&results.aggregate(w, c)),
                        reference: false,
                    })
                    .collect();
                if with_paper && w == "doorway" {
                    for (name, (mean, sd)) in [
                        ("published: gamepad", PAPER_GAMEPAD_TIME_S),
                        ("published: DPI", PAPER_DPI_TIME_S),
                    ] {
                        entries.push(BoxEntry {
                            series: name.to_string(),
                            dist: Distribution {
                                n: 75,
                                mean,
                                sd,
                                ..Distribution::of([mean])
                            },
                            reference: true,
                        });
                    }
                }
                (w.clone(), entries)
            })
            .collect::<Vec<_>>()
    };
    let plots = [
        (
            "time.svg",
            "Completion time per condition (completed trials; as the paper's Fig. 7)",
            "completion time, s",
            metric(|a| a.time_s, true),
        ),
        (
            "stops.svg",
            "Reorientation stops per trial",
            "stops",
            metric(|a| a.stops, false),
        ),
        (
            "pull.svg",
            "Mean pull per trial (the larger gripper's force)",
            "mean pull, N",
            metric(|a| a.mean_pull_n, false),
        ),
    ];
    let _ = writeln!(
        md,
        "\n## Figures\n\nBoxes from the first to the third quartile with the median; whiskers \
         to the smallest and largest trial. Beside the doorway's times, dashed: the paper's \
         published mean ± σ."
    );
    for (file, title, label, groups) in plots {
        figures.push((file.to_string(), box_plot(title, label, &groups)));
        let _ = writeln!(md, "\n![{title}]({figures_dir}/{file})");
    }
    let _ = writeln!(
        md,
        "\n### Paths (as the paper's Fig. 6)\n\nThe base centre of every participant's first \
         trial per condition; dashed, the path the guide walks."
    );
    for world in worlds {
        let name = world.name();
        let panels: Vec<(String, Vec<&[[f32; 2]]>)> = results
            .conditions
            .iter()
            .map(|c| {
                (
                    c.clone(),
                    results
                        .cell(name, c)
                        .filter(|r| r.trial == 1)
                        .map(|r| r.path_m.as_slice())
                        .collect(),
                )
            })
            .collect();
        let file = format!("paths-{name}.svg");
        figures.push((
            file.clone(),
            paths_plot(&format!("Paths: {name}"), &world.world, &panels),
        ));
        let _ = writeln!(md, "\n![Paths: {name}]({figures_dir}/{file})");
    }

    let _ = writeln!(md, "\n{CANNOT_STAND_IN}");
    (md, figures)
}

#[derive(Serialize)]
struct CellJson {
    world: String,
    condition: String,
    aggregate: Aggregate,
}

fn mark(ok: bool) -> &'static str {
    if ok { "" } else { " ✗" }
}

fn num(v: f64, digits: usize) -> String {
    if v.is_finite() {
        format!("{v:.digits$}")
    } else {
        "–".to_string()
    }
}

/// What the simulated study does not show.
const CANNOT_STAND_IN: &str = "## What a simulation cannot stand in for\n\n\
- **People.** The participants are models (docs/SCENARIOS.md, \"The guide\"): they walk a \
  path drawn into the world, pull by a stated rule and never learn, tire, hesitate, talk or \
  change their minds; where the path doubles back a condition may have them turn the robot \
  on the spot (`+spin_turns`) or with a three-point turn (`+three_point_turns`), every \
  participant the same way, and the loops are the ones drawn into the worlds' paths. The \
  paper's participants chose their own routes (Fig. 6: loops and three-point turns), learnt \
  over five trials and answered a questionnaire (Table III) no simulation can fill in. Comfort, trust and effort as felt are not measured here; the pull \
  force is a proxy.\n\
- **The robot's body.** Arms, base and wheels are rigid-body models with the description's \
  parameters; friction, cable drag, backlash, the series-elastic actuators' own dynamics \
  beyond their stiffness, and sensor calibration are simplified or absent. Contact with a \
  wall is counted, not simulated: the robot passes through it.\n\
- **The network and the computers.** Trials run the node cores in process, in lockstep; the \
  latencies, losses and clock trouble of the real Zenoh links are tested elsewhere \
  (tests/multiprocess.rs, tests/netns_topology.rs), not here.\n\
- **Statistics.** The participants are drawn from stated ranges, not from a population; \
  differences between conditions are of these models and seeds, and a figure's spread is \
  the models' variation, not people's.\n";

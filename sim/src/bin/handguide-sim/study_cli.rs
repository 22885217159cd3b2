//! `handguide-sim study`: the shell around `handguide_sim::study` (arguments, thread pool,
//! progress bar, files).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use handguide_sim::study::report::{self, RunInfo};
use handguide_sim::study::{Condition, Hands, StudySpec, StudyWorld, run_study};

/// Arguments of `handguide-sim study`.
#[derive(Debug, clap::Args)]
pub struct StudyArgs {
    /// A world: a built-in name or a world file (repeat; default: the study's seven).
    #[arg(long = "world", value_name = "NAME|FILE")]
    worlds: Vec<String>,
    /// A condition: `paper`, `gamepad`, `improved`, each with any `+feature`/`-feature`
    /// (exact, gains, admittance, min_radius, spin, one_hand, slow_steer, steer_comp, and what
    /// the participants do where the path doubles back: spin_turns or three_point_turns);
    /// repeat (default: paper, gamepad, improved).
    #[arg(long = "condition", value_name = "COND")]
    conditions: Vec<String>,
    /// Simulated participants.
    #[arg(long, default_value_t = 15)]
    participants: u32,
    /// Trials per participant, condition and world.
    #[arg(long, default_value_t = 5)]
    trials: u32,
    /// Seed of the participants and their trials.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// How participants hold the robot: both, mixed (2 in 3 both, else one hand), left, right.
    #[arg(long, default_value = "mixed", value_parser = parse_hands)]
    hands: Hands,
    /// A trial not complete after this long counts as not completed.
    #[arg(long, value_name = "S", default_value_t = 240.0)]
    time_limit_s: f64,
    /// Worker threads (default: the machine's cores). The results do not depend on it.
    #[arg(long, value_name = "N")]
    threads: Option<usize>,
    /// Writes `trials.csv` (one row per trial) and `trials.json` (every trial's full
    /// metrics) here.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Writes `DIR/STUDY.md` and its figures, CSV and aggregates in `DIR/study/`.
    #[arg(long, value_name = "DIR")]
    report: Option<PathBuf>,
    /// No progress bar, no summary table.
    #[arg(long, short)]
    quiet: bool,
}

fn parse_hands(s: &str) -> Result<Hands, String> {
    Hands::parse(s).ok_or_else(|| format!("`{s}` is not one of both, mixed, left, right"))
}

/// Runs the study the arguments describe and writes its files.
pub fn run(args: &StudyArgs) -> Result<(), String> {
    let worlds: Vec<String> = if args.worlds.is_empty() {
        StudySpec::default_worlds()
            .into_iter()
            .map(String::from)
            .collect()
    } else {
        args.worlds.clone()
    };
    let conditions: Vec<String> = if args.conditions.is_empty() {
        StudySpec::DEFAULT_CONDITIONS.map(String::from).to_vec()
    } else {
        args.conditions.clone()
    };
    let spec = StudySpec {
        worlds: worlds
            .iter()
            .map(|w| StudyWorld::load(w))
            .collect::<Result<_, _>>()
            .map_err(|e| e.to_string())?,
        conditions: conditions
            .iter()
            .map(|c| Condition::parse(c))
            .collect::<Result<_, _>>()
            .map_err(|e| e.to_string())?,
        participants: args.participants,
        trials: args.trials,
        seed: args.seed,
        hands: args.hands,
        time_limit_s: args.time_limit_s,
        path_period_s: if args.report.is_some() { 0.1 } else { 0.0 },
    };
    spec.validate().map_err(|e| e.to_string())?;
    // Refuse an output path we cannot write before hours of trials, not after.
    for dir in [&args.out, &args.report].into_iter().flatten() {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    }
    let threads = args.threads.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    });
    if threads == 0 {
        return Err("--threads must be at least 1".into());
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| format!("cannot start {threads} threads: {e}"))?;
    let total = spec.trial_count() as u64;
    let bar = if args.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        let bar = indicatif::ProgressBar::new(total);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} trials, eta {eta} {msg}",
            )
            .map_err(|e| e.to_string())?
            .progress_chars("=> "),
        );
        bar.enable_steady_tick(Duration::from_millis(500));
        bar
    };
    let wall = Instant::now();
    let results = pool
        .install(|| {
            run_study(&spec, &|r| {
                bar.set_message(format!("{} {}", r.world, r.condition));
                bar.inc(1);
            })
        })
        .map_err(|e| e.to_string())?;
    bar.finish_and_clear();
    let wall_s = wall.elapsed().as_secs_f64();
    let simulated_s: f64 = results.results.iter().map(|r| r.summary.duration_s).sum();
    let csv = results.to_csv();
    if let Some(dir) = &args.out {
        write(&dir.join("trials.csv"), &csv)?;
        let json = serde_json::to_string_pretty(&results).map_err(|e| e.to_string())?;
        write(&dir.join("trials.json"), &(json + "\n"))?;
    }
    if let Some(dir) = &args.report {
        let info = RunInfo {
            command: command_line(args, &worlds, &conditions),
            threads,
            wall_s,
            simulated_s,
            hands: format!("{:?}", args.hands).to_lowercase(),
            time_limit_s: args.time_limit_s,
        };
        let (md, figures) = report::render(&results, &spec.worlds, &info, "study");
        let fig_dir = dir.join("study");
        std::fs::create_dir_all(&fig_dir)
            .map_err(|e| format!("cannot create {}: {e}", fig_dir.display()))?;
        write(&dir.join("STUDY.md"), &md)?;
        for (name, text) in figures {
            write(&fig_dir.join(name), &text)?;
        }
        write(&fig_dir.join("trials.csv"), &csv)?;
    }
    if !args.quiet {
        println!(
            "{} trials in {wall_s:.1} s wall ({threads} threads), {simulated_s:.0} s simulated",
            results.results.len()
        );
        println!(
            "{:<12} {:<28} {:>9} {:>14} {:>7} {:>6} {:>8}",
            "world", "condition", "completed", "time mean (sd)", "stops", "coll.", "pull N"
        );
        for w in &results.worlds {
            for c in &results.conditions {
                let a = results.aggregate(w, c);
                println!(
                    "{:<12} {:<28} {:>4}/{:<4} {:>7.1} ({:>4.1}) {:>7.2} {:>6} {:>8.1}",
                    w,
                    c,
                    a.completed,
                    a.trials,
                    a.time_s.mean,
                    a.time_s.sd,
                    a.stops.mean,
                    a.collisions,
                    a.mean_pull_n.mean
                );
            }
        }
    }
    Ok(())
}

fn write(path: &Path, text: &str) -> Result<(), String> {
    std::fs::write(path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// The command that regenerates this study (for the report).
fn command_line(args: &StudyArgs, worlds: &[String], conditions: &[String]) -> String {
    let mut cmd = String::from("cargo run --release -p handguide-sim -- study");
    if !args.worlds.is_empty() {
        for w in worlds {
            cmd.push_str(&format!(" --world {w}"));
        }
    }
    if !args.conditions.is_empty() {
        for c in conditions {
            cmd.push_str(&format!(" --condition {c}"));
        }
    }
    cmd.push_str(&format!(
        " --participants {} --trials {} --seed {} --hands {}",
        args.participants,
        args.trials,
        args.seed,
        format!("{:?}", args.hands).to_lowercase()
    ));
    if args.time_limit_s != 240.0 {
        cmd.push_str(&format!(" --time-limit-s {}", args.time_limit_s));
    }
    if let Some(dir) = &args.report {
        cmd.push_str(&format!(" --report {}", dir.display()));
    }
    cmd
}

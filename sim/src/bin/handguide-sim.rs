//! `handguide-sim`: plays one scenario headless through the node cores in process (the
//! runner: no Zenoh) and reports its metrics.
//!
//! ```text
//! handguide-sim --scenario doorway                       # a built-in scenario
//! handguide-sim --scenario my.toml --seed 7 --summary out.json
//! handguide-sim --list
//! handguide-sim study --participants 15 --trials 5 --report docs   # docs/STUDY.md
//! ```
//!
//! Exit status: 0 when the run completed, 1 when it ran out of time, 2 on a bad scenario or
//! argument. `study` exits 0 once it has written its results (whatever they are), 2 on a bad
//! argument or when a trial cannot run.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::Parser;
use handguide_cores::arm::{ArmCoreConfig, ImpedanceLoop};
use handguide_sim::runner::{Runner, Snapshot, StackConfig};
use handguide_sim::scenario::Scenario;

/// Plays a handguide scenario headless (deterministic, faster than real time), or runs a
/// simulated user study (`study`).
#[derive(Debug, Parser)]
#[command(
    name = "handguide-sim",
    version,
    about,
    args_conflicts_with_subcommands = true,
    subcommand_negates_reqs = true
)]
struct Args {
    #[command(subcommand)]
    command: Option<Command>,
    /// A built-in scenario name (see --list) or a scenario file path.
    #[arg(
        long,
        short,
        value_name = "NAME|FILE",
        required_unless_present = "list"
    )]
    scenario: Option<String>,
    /// Overrides the scenario's seed.
    #[arg(long, value_name = "N")]
    seed: Option<u64>,
    /// Writes the run's metrics as JSON to this file (`-` for stdout).
    #[arg(long, value_name = "FILE")]
    summary: Option<PathBuf>,
    /// Writes a CSV trace (time, pose, twists, steering state, forces, clearance) to this
    /// file.
    #[arg(long, value_name = "FILE")]
    trace: Option<PathBuf>,
    /// Trace every N-th physics step.
    #[arg(long, value_name = "N", default_value_t = 10)]
    trace_every: u64,
    /// Lists the built-in scenarios and exits.
    #[arg(long)]
    list: bool,
    /// Prints nothing but errors (and the JSON if --summary is `-`).
    #[arg(long, short)]
    quiet: bool,
    /// Where the arm node closes each joint's spring and damper: in the joint modules (the
    /// default) or on the host, at the CAN exchange rate (docs/NODES.md).
    #[arg(long, value_name = "WHERE", default_value = "modules", value_parser = parse_impedance_loop)]
    impedance_loop: ImpedanceLoop,
}

fn parse_impedance_loop(s: &str) -> Result<ImpedanceLoop, String> {
    match s {
        "modules" => Ok(ImpedanceLoop::Modules),
        "host" => Ok(ImpedanceLoop::Host),
        other => Err(format!("`{other}`: expected `modules` or `host`")),
    }
}

#[derive(Debug, clap::Subcommand)]
enum Command {
    /// The paper's study in simulation: participants × trials × conditions × worlds through
    /// the node cores, in parallel; writes the trials as CSV and, with --report, a markdown
    /// page with its figures (docs/STUDY.md).
    Study(study_cli::StudyArgs),
}

#[path = "handguide-sim/study_cli.rs"]
mod study_cli;

fn main() -> ExitCode {
    let args = Args::parse();
    if let Some(Command::Study(study)) = &args.command {
        return match study_cli::run(study) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("handguide-sim study: error: {e}");
                ExitCode::from(2)
            }
        };
    }
    if args.list {
        for name in Scenario::builtin_names() {
            say(name);
        }
        return ExitCode::SUCCESS;
    }
    match run(&args) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("handguide-sim: error: {e}");
            ExitCode::from(2)
        }
    }
}

/// Prints a line to stdout, ignoring a closed pipe (`handguide-sim ... | head`).
fn say(text: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stdout().lock(), "{text}");
}

const TRACE_HEADER: &str = "t_s,x_m,y_m,yaw_rad,vx_mps,vy_mps,wz_radps,cmd_x_mps,cmd_y_mps,\
cmd_yaw_radps,req_x_mps,req_y_mps,req_yaw_radps,steering,stops,\
f_left_x_n,f_left_y_n,f_left_z_n,f_right_x_n,f_right_y_n,f_right_z_n,\
est_left_x_n,est_left_y_n,est_left_z_n,est_right_x_n,est_right_y_n,est_right_z_n,\
q_left_rad,q_right_rad,clearance_m,clearance_with_arms_m,progress\n";

fn trace_row(out: &mut String, s: &Snapshot) {
    use std::fmt::Write;
    let f = |v: Option<nalgebra::Vector3<f64>>| v.unwrap_or_else(nalgebra::Vector3::zeros);
    let (fl, fr) = (f(s.force_base_n[0]), f(s.force_base_n[1]));
    let (el, er) = (s.estimated_force_base_n[0], s.estimated_force_base_n[1]);
    let q = |q: &[f64]| {
        q.iter()
            .map(|v| format!("{v:.4}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    let _ = writeln!(
        out,
        "{:.3},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4},{:?},{},\
         {:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{},{},{:.4},{:.4},{:.4}",
        s.t_s,
        s.pose.x_m,
        s.pose.y_m,
        s.pose.yaw_rad,
        s.body_twist.x_mps,
        s.body_twist.y_mps,
        s.body_twist.yaw_radps,
        s.twist_cmd.x_mps,
        s.twist_cmd.y_mps,
        s.twist_cmd.yaw_radps,
        s.twist_requested.x_mps,
        s.twist_requested.y_mps,
        s.twist_requested.yaw_radps,
        s.steering_state,
        s.reorientation_stops,
        fl.x,
        fl.y,
        fl.z,
        fr.x,
        fr.y,
        fr.z,
        el.x,
        el.y,
        el.z,
        er.x,
        er.y,
        er.z,
        q(s.q_rad[0]),
        q(s.q_rad[1]),
        s.footprint_clearance.distance_m,
        s.robot_clearance.distance_m,
        s.operator_progress,
    );
}

fn run(args: &Args) -> Result<bool, String> {
    let name = args.scenario.as_deref().unwrap_or_default();
    let mut scenario = Scenario::builtin_or_file(name).map_err(|e| e.to_string())?;
    if let Some(seed) = args.seed {
        scenario = scenario.with_seed(seed).map_err(|e| e.to_string())?;
    }
    if !args.quiet {
        for a in scenario.advice() {
            eprintln!("handguide-sim: warning: {a}");
        }
    }
    let config = StackConfig {
        arm: ArmCoreConfig {
            impedance_loop: args.impedance_loop,
            ..ArmCoreConfig::default()
        },
        ..StackConfig::default()
    };
    let mut runner = Runner::with_config(&scenario, &config).map_err(|e| e.to_string())?;
    let wall = Instant::now();
    let summary = match &args.trace {
        None => runner.run(),
        Some(path) => {
            let mut out = String::from(TRACE_HEADER);
            let every = args.trace_every.max(1);
            let summary = runner.run_with(&mut |s| {
                if s.step.is_multiple_of(every) {
                    trace_row(&mut out, s);
                }
            });
            std::fs::write(path, out)
                .map_err(|e| format!("cannot write trace {}: {e}", path.display()))?;
            summary
        }
    };
    let wall_s = wall.elapsed().as_secs_f64();
    if !args.quiet {
        say(&summary.to_text());
        say(&format!(
            "wall time:            {wall_s:.3} s, real-time factor {:.1}",
            summary.duration_s / wall_s.max(1e-9)
        ));
    }
    if let Some(path) = &args.summary {
        let json = serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())?;
        if path.as_os_str() == "-" {
            say(&json);
        } else {
            std::fs::write(path, json + "\n")
                .map_err(|e| format!("cannot write summary {}: {e}", path.display()))?;
        }
    }
    Ok(summary.completed)
}

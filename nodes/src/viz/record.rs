//! Simulation runs with the visualiser attached.

use std::path::Path;

use handguide_sim::runner::{RunSummary, Runner};
use handguide_sim::scenario::Scenario;

use super::{EventLevel, RecordingStream, Sink, Visualiser, VizConfig, VizError, open_sink};

/// `<scenario> seed <seed>`: the name recordings of a scenario run get.
pub fn recording_name(scenario: &Scenario) -> String {
    format!("{} seed {}", scenario.name(), scenario.seed)
}

/// Plays `scenario` (its own seed: use [`Scenario::with_seed`] for another) with a
/// [`Visualiser`] writing to `rec`, and returns the run's metrics.
///
/// The world and the robot are logged static first, then every physics step goes through
/// [`Visualiser::log_snapshot`] (decimated by `config.snapshot_rate_hz`), with a `run start`
/// and a `run end` event and the summary at the end. Wall-clock `log_time` is turned off on
/// `rec`: a sim recording has only `sim_time`. `rec` is dropped on return, so if it was the
/// last handle the data is on disk (or sent) when this returns.
pub fn run_visualised(
    scenario: &Scenario,
    rec: RecordingStream,
    config: &VizConfig,
) -> Result<RunSummary, VizError> {
    let mut runner = Runner::new(scenario)?;
    rec.set_log_time_enabled(false);
    let mut viz =
        Visualiser::new(rec, &scenario.robot, &scenario.world)?.with_config(config.clone())?;
    viz.set_time_ns(runner.now_ns());
    viz.log_world()?;
    viz.log_event(
        EventLevel::Info,
        &format!(
            "run start: scenario `{}` seed {}, {} operator, up to {:.0} s",
            scenario.name(),
            scenario.seed,
            scenario.operator.kind(),
            scenario.file.duration_s
        ),
    )?;

    let mut failed = None;
    let summary = runner.run_with(&mut |snapshot| {
        if failed.is_none()
            && let Err(e) = viz.log_snapshot(snapshot)
        {
            failed = Some(e);
        }
    });
    if let Some(e) = failed {
        return Err(e);
    }
    viz.log_summary(&summary)?;
    viz.flush()?;
    Ok(summary)
}

/// [`run_visualised`] into an `.rrd` file at `path` (what `handguide sim --save FILE.rrd`
/// calls). The file is complete when this returns.
pub fn record_run(
    scenario: &Scenario,
    path: &Path,
    config: &VizConfig,
) -> Result<RunSummary, VizError> {
    let rec = open_sink(&Sink::Save(path.to_owned()), &recording_name(scenario))?;
    run_visualised(scenario, rec, config)
}

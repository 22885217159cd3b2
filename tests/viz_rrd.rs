//! `.rrd` recording of sim runs, read back with rerun's own decoder: the entity paths of
//! `docs/VISUALISATION.md` are there, with the right kind of data, static where static, and as
//! many base poses on `sim_time` as the duration and the decimation call for.
#![cfg(feature = "viz")]
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;

use handguide::viz::{self, VizConfig, paths};
use handguide_sim::runner::RunSummary;
use handguide_sim::scenario::Scenario;

mod support;
use support::rrd::{Entity, read_rrd, temp_rrd};

fn record(scenario: &Scenario, name: &str, config: &VizConfig) -> (RunSummary, PathBuf, u64) {
    let path = temp_rrd(name);
    let summary = viz::record_run(scenario, &path, config).unwrap();
    let bytes = std::fs::metadata(&path).unwrap().len();
    (summary, path, bytes)
}

fn has_component(e: &Entity, archetype: &str) -> bool {
    e.has(archetype)
}

/// The first seconds of the doorway run (the guide takes both grippers and starts walking).
#[test]
fn doorway_recording_reads_back_with_the_documented_layout() {
    let mut scenario = Scenario::builtin("doorway").unwrap();
    scenario.file.duration_s = 6.0;
    let config = VizConfig::default();
    let (summary, path, bytes) = record(&scenario, "doorway", &config);
    let entities = read_rrd(&path);
    eprintln!(
        "doorway {:.1} s: {bytes} bytes, {} entities",
        summary.duration_s,
        entities.len()
    );
    for (name, e) in &entities {
        eprintln!(
            "  {name}: static {} temporal {} ({} sim_time values)",
            e.static_rows,
            e.temporal_rows,
            e.sim_times.len()
        );
    }
    let get = |p: &str| {
        entities
            .get(p)
            .unwrap_or_else(|| panic!("entity `{p}` missing; have {:?}", entities.keys()))
    };

    // Static world and robot model, logged once.
    for p in [
        paths::WORLD,
        paths::WALLS,
        paths::DOOR,
        "world/regions/goal",
        "world/paths/guide",
        paths::BASE,
    ] {
        let e = get(p);
        assert!(e.static_rows >= 1 && e.temporal_rows == 0, "{p}: {e:?}");
    }
    assert!(has_component(get(paths::WALLS), "LineStrips3D"));
    assert!(has_component(get(paths::BASE), "Boxes3D"));

    // The base pose: one Transform3D per logged snapshot, at 50 Hz of sim time.
    let expected = summary.duration_s * config.snapshot_rate_hz;
    let robot = get(paths::ROBOT);
    assert!(
        has_component(robot, "Transform3D"),
        "{:?}",
        robot.components
    );
    let n = robot.sim_times.len() as f64;
    assert!(
        n >= 0.8 * expected && n <= 1.05 * expected + 1.0,
        "{n} base poses for {expected} expected"
    );
    assert_eq!(robot.temporal_rows, robot.sim_times.len());
    let span_s = (robot.sim_times.last().unwrap() - robot.sim_times.first().unwrap()) as f64 * 1e-9;
    assert!(
        span_s > summary.duration_s - 0.1,
        "poses span {span_s} s of {} s",
        summary.duration_s
    );
    // Only sim_time: no wall-clock timeline in a sim recording.
    assert!(robot.timelines.is_empty(), "{:?}", robot.timelines);

    // Wheels, arms, forces, twists, per snapshot.
    let rr = 0.8 * expected;
    for p in [
        paths::wheel("front_left"),
        paths::wheel_drive("front_left"),
        paths::arm_links(handguide_protocol::robot::ArmSide::Left),
        paths::gripper(handguide_protocol::robot::ArmSide::Right),
        paths::force_estimated(handguide_protocol::robot::ArmSide::Left),
        paths::TWIST_EXECUTED.to_string(),
    ] {
        let e = get(&p);
        assert!(e.sim_times.len() as f64 >= rr, "{p}: {}", e.sim_times.len());
    }
    // The guide pulls from the first step: applied-force arrows on both sides.
    for side in ["left", "right"] {
        let e = get(&format!("world/forces/{side}/applied"));
        assert!(has_component(e, "Arrows3D"));
        assert!(e.sim_times.len() as f64 >= 0.5 * expected, "{side}: {e:?}");
    }

    // Time series.
    for p in [
        "plots/force/left/applied",
        "plots/force/right/estimated",
        "plots/velocity/x/requested",
        "plots/velocity/x/executed",
        "plots/velocity/x/actual",
        "plots/velocity/yaw/executed",
        paths::PLOT_STEERING_STATE,
        paths::PLOT_REORIENTATION_STOPS,
        paths::PLOT_CLEARANCE_FOOTPRINT,
    ] {
        let e = get(p);
        assert!(has_component(e, "Scalars"), "{p}: {:?}", e.components);
        assert!(e.static_rows >= 1, "{p}: series style is static");
        assert!(e.sim_times.len() as f64 >= rr, "{p}: {}", e.sim_times.len());
    }

    // Events: run start and end.
    let events = get(paths::EVENTS);
    assert!(has_component(events, "TextLog"));
    eprintln!("events: {:#?}", events.texts);
    assert!(events.texts.iter().any(|t| t.starts_with("run start")));
    assert!(events.texts.iter().any(|t| t.starts_with("run end")));
    // Chunked by size, not wall time: a few hundred KB per simulated second at most.
    assert!(
        (bytes as f64) < 400e3 * summary.duration_s,
        "{bytes} bytes for {} s",
        summary.duration_s
    );
    let _ = std::fs::remove_file(&path);
}

/// Decimation is configurable: a scripted pull at 20 Hz gives 20 poses per simulated second.
#[test]
fn snapshot_rate_sets_the_number_of_poses() {
    // With the paper's gain set (the linear law) the sideways pull asks the moving base for
    // new headings twice, so the recording has reorientation events to check; the default
    // admittance rises slowly enough that the wheels steer on the way (no stop).
    let mut scenario = Scenario::builtin("pull-sideways").unwrap();
    scenario.file.gain_set = Some("paper".into());
    let config = VizConfig {
        snapshot_rate_hz: 20.0,
        ..VizConfig::default()
    };
    let (summary, path, bytes) = record(&scenario, "pull-sideways", &config);
    let entities = read_rrd(&path);
    let n = entities[paths::ROBOT].sim_times.len() as f64;
    let expected = summary.duration_s * 20.0;
    eprintln!(
        "pull-sideways {:.1} s at 20 Hz: {n} poses ({expected} expected), {bytes} bytes",
        summary.duration_s
    );
    assert!(
        n >= 0.8 * expected && n <= expected + 1.0,
        "{n} vs {expected}"
    );
    let events = &entities[paths::EVENTS].texts;
    eprintln!("events: {events:#?}");
    let start = events
        .iter()
        .position(|t| t.starts_with("reorientation start"))
        .unwrap_or_else(|| panic!("no reorientation start in {events:?}"));
    assert!(
        events[start..]
            .iter()
            .any(|t| t.starts_with("reorientation end")),
        "{events:?}"
    );
    let _ = std::fs::remove_file(&path);
}

/// The whole doorway run (about 26 s simulated, through the node cores in process) recorded
/// and read back; also what the screenshot in docs/VISUALISATION.md is made from:
/// `HANDGUIDE_RRD=doorway.rrd cargo test --test viz_rrd full_doorway_run` keeps the file.
#[test]
fn full_doorway_run() {
    let scenario = Scenario::builtin("doorway").unwrap();
    let path =
        std::env::var_os("HANDGUIDE_RRD").map_or_else(|| temp_rrd("doorway-full"), PathBuf::from);
    let summary = viz::record_run(&scenario, &path, &VizConfig::default()).unwrap();
    let bytes = std::fs::metadata(&path).unwrap().len();
    let entities = read_rrd(&path);
    let n = entities[paths::ROBOT].sim_times.len() as f64;
    eprintln!(
        "{}: {:?} after {:.1} s, {n} poses, {bytes} bytes, events {:#?}",
        path.display(),
        summary.end_reason,
        summary.duration_s,
        entities[paths::EVENTS].texts
    );
    assert!(summary.completed, "{summary:?}");
    assert!(n >= 0.8 * summary.duration_s * VizConfig::default().snapshot_rate_hz);
}

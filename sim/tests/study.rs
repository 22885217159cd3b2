//! The study runner (`handguide_sim::study`) on small studies: the same seed gives the same
//! CSV whatever the number of threads; the `paper` condition shows the paper's qualitative
//! findings (section V–VI); each improvement changes what it claims to change, measured
//! against the condition without it. Every trial runs the node cores (`Runner`).
//!
//! The figures quoted are from the release build (`handguide-sim study`); the debug build
//! runs the same code and the bounds leave room for it.

#![allow(clippy::unwrap_used)]

use handguide_sim::study::{Condition, Hands, StudyResults, StudySpec, StudyWorld, run_study};

fn spec(worlds: &[&str], conditions: &[&str], participants: u32, hands: Hands) -> StudySpec {
    StudySpec {
        worlds: worlds
            .iter()
            .map(|w| StudyWorld::load(w).unwrap())
            .collect(),
        conditions: conditions
            .iter()
            .map(|c| Condition::parse(c).unwrap())
            .collect(),
        participants,
        trials: 1,
        seed: 1,
        hands,
        time_limit_s: 240.0,
        path_period_s: 0.0,
    }
}

fn run(spec: &StudySpec, threads: usize) -> StudyResults {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(|| run_study(spec, &|_| {}))
        .unwrap()
}

#[test]
fn same_seed_same_csv_with_one_and_two_threads_and_another_seed_differs() {
    let mut s = spec(&["clutter"], &["paper", "improved"], 2, Hands::Mixed);
    s.trials = 2;
    let one = run(&s, 1).to_csv();
    let two = run(&s, 2).to_csv();
    assert_eq!(one, two);
    let lines: Vec<&str> = one.lines().collect();
    assert_eq!(lines.len(), 1 + 2 * 2 * 2, "{one}");
    let columns = lines[0].split(',').count();
    assert!(
        lines.iter().all(|l| l.split(',').count() == columns),
        "{one}"
    );
    // World-major, then condition, participant, trial.
    assert!(lines[1].starts_with("clutter,paper,1,1,"), "{}", lines[1]);
    assert!(
        lines[8].starts_with("clutter,improved,2,2,"),
        "{}",
        lines[8]
    );
    // Trials of one participant differ (their seeds do), and so does another study seed.
    assert_ne!(lines[1].split(',').nth(5), lines[2].split(',').nth(5));
    s.seed = 2;
    assert_ne!(run(&s, 2).to_csv(), one);
}

/// The paper (section V–VI): the gamepad was faster than the DPI on average, the DPI could
/// not turn on the spot, and its users stopped to reorient. Measured (release, 3 people,
/// both hands): doorway `paper` 57.7 s, 1.0 stop, 0.03 rad turned on the spot per trial;
/// `gamepad` 50.4 s, no stop, 3.0 rad; U-turn `paper` 12.3 stops, `gamepad` 0. The project's
/// `improved` is faster than both (26.9 s) with no stop.
#[test]
fn the_paper_condition_shows_the_papers_findings() {
    let r = run(
        &spec(
            &["doorway", "u-turn"],
            &["paper", "gamepad", "improved"],
            3,
            Hands::Both,
        ),
        2,
    );
    let paper = r.aggregate("doorway", "paper");
    let pad = r.aggregate("doorway", "gamepad");
    let ours = r.aggregate("doorway", "improved");
    for a in [&paper, &pad, &ours] {
        assert_eq!(a.completed, a.trials, "{a:?}");
    }
    assert!(pad.time_s.mean < paper.time_s.mean, "{pad:?}\n{paper:?}");
    assert!(paper.on_spot_turn_rad.mean < 0.2, "{paper:?}");
    assert!(pad.on_spot_turn_rad.mean > 1.0, "{pad:?}");
    let stops =
        |c: &str| r.aggregate("doorway", c).stops.mean + r.aggregate("u-turn", c).stops.mean;
    assert!(
        stops("paper") > stops("gamepad") + 2.0,
        "{} {}",
        stops("paper"),
        stops("gamepad")
    );
    assert!(ours.time_s.mean < pad.time_s.mean, "{ours:?}");
    assert!(stops("improved") <= 0.2 * stops("paper"));
}

/// Each improvement against the condition without it (release, 3 people, both hands):
/// the exact estimator halves the pull the paper's needs (20.5 → 11.1 N) and the time
/// (57.7 → 27.2 s); without the admittance the yaw saws (5.9 → 43 rad/s³); without the
/// minimum turning radius the U-turn needs reorientation stops (0 → 2.3); the spin gesture
/// changes nothing for people who never raise an arm (the same trials bit for bit).
#[test]
fn each_improvement_changes_what_it_claims() {
    let r = run(
        &spec(
            &["doorway"],
            &[
                "paper",
                "paper+exact",
                "improved",
                "improved-admittance",
                "improved-spin",
            ],
            3,
            Hands::Both,
        ),
        2,
    );
    let a = |c: &str| r.aggregate("doorway", c);
    assert!(
        a("paper+exact").mean_pull_n.mean < 0.7 * a("paper").mean_pull_n.mean,
        "{:?}\n{:?}",
        a("paper+exact"),
        a("paper")
    );
    assert!(a("paper+exact").time_s.mean < 0.7 * a("paper").time_s.mean);
    assert!(
        a("improved-admittance").yaw_jerk_rms_radps3.mean
            > 3.0 * a("improved").yaw_jerk_rms_radps3.mean,
        "{:?}\n{:?}",
        a("improved-admittance"),
        a("improved")
    );
    let rows = |c: &str| -> Vec<String> {
        r.cell("doorway", c)
            .map(|t| t.csv_row().replacen(c, "", 1))
            .collect()
    };
    assert_eq!(rows("improved"), rows("improved-spin"));

    let u = run(
        &spec(
            &["u-turn"],
            &["improved", "improved-min_radius"],
            3,
            Hands::Both,
        ),
        2,
    );
    let with = u.aggregate("u-turn", "improved");
    let without = u.aggregate("u-turn", "improved-min_radius");
    assert!(
        with.stops.mean + 1.0 <= without.stops.mean,
        "{with:?}\n{without:?}"
    );
}

/// One-handed guiding: people holding the left gripper alone walk the doorway without
/// touching it; with the paper's full moment the robot yaws away from the held side into
/// the jambs (release, 3 people: 0 against 6 collisions).
#[test]
fn one_handed_guiding_keeps_a_left_handed_guide_off_the_door() {
    let r = run(
        &spec(
            &["doorway"],
            &["improved", "improved-one_hand"],
            3,
            Hands::Left,
        ),
        2,
    );
    let with = r.aggregate("doorway", "improved");
    let without = r.aggregate("doorway", "improved-one_hand");
    assert!(r.results.iter().all(|t| t.hands == "left"));
    assert_eq!((with.completed, with.collisions), (3, 0), "{with:?}");
    assert!(without.collisions >= 2, "{without:?}");
}

/// One-handed guiding through the 75 cm door: a forward pull's lateral part mostly turns the
/// robot, as a leash at the hand would (`ONE_HAND_CRAB_SHARE`); with the full lateral force
/// it crabbed after the loop's turn and the unheld arm brushed the jamb on the way out
/// (release, 3 people holding the left gripper: 2 contacts before, 0 now; 15 people: 13
/// before, 0 now).
#[test]
fn left_handed_guides_take_the_75_cm_door_without_brushing_the_jamb() {
    let r = run(&spec(&["door-75"], &["improved"], 3, Hands::Left), 2);
    let a = r.aggregate("door-75", "improved");
    assert!(r.results.iter().all(|t| t.hands == "left"));
    assert_eq!((a.completed, a.collisions), (3, 0), "{a:?}");
}

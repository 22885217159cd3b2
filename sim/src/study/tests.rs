use super::*;
use crate::scenario::NodeParam;

#[test]
fn conditions_parse_with_their_features_and_bad_words_are_named() {
    let paper = Condition::parse("paper").unwrap();
    assert_eq!(paper.interface, Interface::Dpi);
    assert!(Feature::ALL.iter().all(|f| !paper.features.has(*f)));
    let improved = Condition::parse("improved").unwrap();
    assert!(improved.features.has(Feature::Exact) && !improved.features.has(Feature::SteerComp));
    let pad = Condition::parse("gamepad+slow_steer").unwrap();
    assert_eq!(pad.interface, Interface::Gamepad);
    assert!(pad.features.has(Feature::SlowSteer));
    let mixed = Condition::parse("improved-min_radius-spin+steer_comp").unwrap();
    assert!(!mixed.features.has(Feature::MinRadius) && !mixed.features.has(Feature::Spin));
    assert!(mixed.features.has(Feature::SteerComp) && mixed.features.has(Feature::Exact));
    for (bad, says) in [
        ("", "no base condition"),
        ("papr", "unknown base condition `papr`"),
        ("paper+exactly", "unknown feature `exactly`"),
        ("paper-exact", "changes nothing"),
        ("improved+exact", "changes nothing"),
        ("paper+", "unknown feature ``"),
    ] {
        let e = Condition::parse(bad).unwrap_err().to_string();
        assert!(e.contains(says), "{bad}: {e}");
        assert!(
            e.contains("min_radius"),
            "{bad}: the error lists the features: {e}"
        );
    }
}

/// What the participants do where the path doubles back reaches them as their parameter,
/// one manoeuvre at a time: `spin_turns` and `three_point_turns` together are refused.
#[test]
fn the_hairpin_manoeuvre_reaches_the_participant_and_one_is_chosen() {
    let world = StudyWorld::load("u-turn").unwrap();
    let p = Participant::draw(1, 1, Hands::Both);
    let guide = |condition: &str| match trial_scenario(
        &world,
        &Condition::parse(condition).unwrap(),
        &p,
        1,
        60.0,
    )
    .unwrap()
    .operator
    {
        Operator::Guide { params, .. } => params,
        other => panic!("{condition}: {other:?}"),
    };
    let plain = guide("improved");
    assert_eq!(
        (plain.spin_above_rad, plain.three_point_above_rad),
        (0.0, 0.0)
    );
    let spin = guide("improved+spin_turns");
    assert_eq!(spin.spin_above_rad, GuideParams::SHOWN_SPIN_ABOVE_RAD);
    assert_eq!(spin.three_point_above_rad, 0.0);
    let three = guide("paper+three_point_turns");
    assert_eq!(
        three.three_point_above_rad,
        GuideParams::THREE_POINT_ABOVE_RAD
    );
    assert_eq!(three.spin_above_rad, 0.0);
    assert_eq!(
        GuideParams {
            three_point_above_rad: 0.0,
            ..three
        },
        plain,
        "nothing else of the participant changes"
    );
    let e = Condition::parse("improved+spin_turns+three_point_turns")
        .unwrap_err()
        .to_string();
    assert!(e.contains("one way"), "{e}");
}

fn params(condition: &str) -> Vec<(String, String)> {
    let world = StudyWorld::load("doorway").unwrap();
    let p = Participant::draw(1, 1, Hands::Both);
    let s = trial_scenario(&world, &Condition::parse(condition).unwrap(), &p, 1, 60.0).unwrap();
    s.node_params()
        .into_iter()
        .map(|NodeParam { node, name, value }| (format!("{node}/{name}"), format!("{value:?}")))
        .collect()
}

/// The conditions reach the nodes as the run-time parameters an operator would set.
#[test]
fn each_condition_sets_the_node_parameters_it_names() {
    let paper = params("paper");
    for key in [
        "guide/estimator.mode",
        "guide/guidance.gain_set",
        "guide/guidance.min_turning_radius_m",
        "base/limits.min_turning_radius_m",
        "guide/guidance.spin",
        "guide/guidance.one_hand_ratio",
        "base/steering.slow_until_aligned_rad",
    ] {
        assert!(
            paper.iter().any(|(k, _)| k == key),
            "paper sets {key}: {paper:?}"
        );
    }
    assert!(
        paper
            .iter()
            .any(|(k, v)| k == "guide/guidance.mapping" && v.contains("linear"))
    );
    let improved = params("improved");
    assert!(
        improved
            .iter()
            .all(|(k, _)| k.starts_with("guide/guidance.mapping")
                || k.starts_with("guide/guidance.admittance")),
        "improved sets only what restates the defaults: {improved:?}"
    );
    // One feature on: exactly its own parameters change.
    let exact = params("paper+exact");
    assert!(!exact.iter().any(|(k, _)| k == "guide/estimator.mode"));
    assert_eq!(exact.len() + 1, paper.len());
    // Admittance over Table II's gains brings the robot's virtual mass with it.
    let adm = params("paper+admittance");
    assert!(
        adm.iter()
            .any(|(k, v)| k == "guide/guidance.mapping" && v.contains("admittance"))
    );
    assert!(
        adm.iter()
            .any(|(k, _)| k == "guide/guidance.admittance.mass_kg")
    );
}

#[test]
fn participants_and_trial_seeds_are_reproducible_and_distinct() {
    let a = Participant::draw(7, 3, Hands::Mixed);
    assert_eq!(a, Participant::draw(7, 3, Hands::Mixed));
    assert_ne!(a.seed, Participant::draw(7, 4, Hands::Mixed).seed);
    assert_ne!(a.seed, Participant::draw(8, 3, Hands::Mixed).seed);
    assert_ne!(a.trial_seed(1), a.trial_seed(2));
    a.guide.validate().unwrap();
    a.gamepad.validate().unwrap();
    // Mixed hands: both for about 2 in 3, each single hand for about 1 in 6.
    let holds: Vec<Hold> = (1..=600)
        .map(|n| Participant::draw(1, n, Hands::Mixed).hold)
        .collect();
    let count = |h: Hold| holds.iter().filter(|x| **x == h).count();
    assert!(
        (340..=460).contains(&count(Hold::Both)),
        "{}",
        count(Hold::Both)
    );
    assert!(
        (60..=140).contains(&count(Hold::Left)),
        "{}",
        count(Hold::Left)
    );
    assert!(
        (60..=140).contains(&count(Hold::Right)),
        "{}",
        count(Hold::Right)
    );
    assert_eq!(Participant::draw(1, 5, Hands::Left).hold, Hold::Left);
}

#[test]
fn a_world_without_what_a_study_needs_is_refused_by_name() {
    let e = StudyWorld::load("open").unwrap_err().to_string();
    assert!(e.contains("`open`") && e.contains("`start` pose"), "{e}");
    let e = StudyWorld::load("/no/such/world.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("neither a built-in world"), "{e}");
    let u = StudyWorld::load("u-turn").unwrap();
    assert_eq!(u.end.in_region.as_deref(), Some("return_goal"));
    let l = StudyWorld::load("l-corridor").unwrap();
    assert_eq!(l.end.in_region.as_deref(), Some("goal"));
    assert!(l.end.after_visiting.is_empty() && l.end.operator_finished);
}

#[test]
fn a_bad_spec_is_refused_before_any_trial() {
    let spec = StudySpec {
        worlds: vec![StudyWorld::load("doorway").unwrap()],
        conditions: vec![Condition::parse("paper").unwrap()],
        participants: 0,
        trials: 1,
        seed: 1,
        hands: Hands::Both,
        time_limit_s: 10.0,
        path_period_s: 0.0,
    };
    let e = run_study(&spec, &|_| panic!("no trial runs")).unwrap_err();
    assert!(e.to_string().contains("participants"), "{e}");
    let e = StudySpec {
        time_limit_s: f64::NAN,
        participants: 1,
        ..spec
    }
    .validate()
    .unwrap_err();
    assert!(e.to_string().contains("time_limit_s"), "{e}");
}

#[test]
fn distributions_match_hand_computed_quartiles() {
    let d = Distribution::of([4.0, 1.0, 3.0, 2.0, f64::NAN]);
    assert_eq!(d.n, 4);
    assert_eq!(
        (d.min, d.q1, d.median, d.q3, d.max),
        (1.0, 1.75, 2.5, 3.25, 4.0)
    );
    assert!((d.mean - 2.5).abs() < 1e-12);
    assert!((d.sd - (5.0f64 / 3.0).sqrt()).abs() < 1e-12);
    let e = Distribution::of([]);
    assert_eq!(e.n, 0);
    assert!(e.mean.is_nan());
}

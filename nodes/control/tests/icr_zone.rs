//! The ICR zone and the minimum turning radius at their edges, and what they are for, checked
//! against IRL-1's steering controller (docs/DESIGN.md §4.6).
//!
//! The paper (section III) restricts the direction of travel to (−45°, +45°), `|ẏ| < |ẋ|`, so
//! that "lateral movement was allowed without having to stop to reorient the wheels". The
//! project clamps `|ẏ| ≤ 0.9 |ẋ|` (42°) and, as an option of section VI, limits the turning
//! radius to 0.35 m. These tests drive the real steering controller (IRL-1's wheel layout,
//! ±105° steering range, 1.5 rad/s steer rate) with seeded random command streams through
//! the real limits and count its reorientation stops: the ground truth is what the wheels
//! have to do, not a formula of the limits.

#![allow(clippy::unwrap_used)]

use handguide_control::guidance::{DEFAULT_ICR_ZONE_RATIO, Twist2, TwistLimits};
use handguide_control::steering::{SteeringConfig, SteeringController, SteeringGeometry};
use handguide_protocol::robot::RobotDescription;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};

const DT_S: f64 = 0.01;
const SEEDS: u64 = 16;
const RUN_S: f64 = 60.0;

/// IRL-1's envelope with the given zone ratio and turning radius.
fn limits(icr_zone_ratio: Option<f64>, min_turning_radius_m: Option<f64>) -> TwistLimits {
    let d = RobotDescription::irl1();
    TwistLimits {
        max_linear_mps: d.limits.max_linear_mps,
        max_angular_radps: d.limits.max_angular_radps,
        icr_zone_ratio,
        min_turning_radius_m,
    }
}

/// What a person's pulls ask of the base, as a stream: three Ornstein–Uhlenbeck processes
/// (unit variance, time constant `tau_s`, seeded) mapped to a raw twist by `shape`.
struct Person {
    rng: rand_chacha::ChaCha8Rng,
    state: [f64; 3],
    a: f64,
    s: f64,
}

impl Person {
    fn new(seed: u64, tau_s: f64) -> Self {
        let a = (-DT_S / tau_s).exp();
        Person {
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed),
            state: [0.0; 3],
            a,
            s: (1.0 - a * a).sqrt(),
        }
    }

    fn next(&mut self) -> [f64; 3] {
        for x in &mut self.state {
            // Uniform on ±√3: unit variance.
            let n: f64 = self.rng.random_range(-1.0..1.0) * 3f64.sqrt();
            *x = self.a * *x + self.s * n;
        }
        self.state
    }
}

/// Reorientation stops of IRL-1's steering controller over `SEEDS` runs of `RUN_S`, each
/// command the person's raw twist through `limits` (not a spin: the radius limit applies).
fn stops(limits: &TwistLimits, tau_s: f64, shape: impl Fn([f64; 3]) -> Twist2) -> u64 {
    let geometry = SteeringGeometry::from_description(&RobotDescription::irl1().base).unwrap();
    (0..SEEDS)
        .map(|seed| {
            let mut c =
                SteeringController::new(geometry.clone(), SteeringConfig::default()).unwrap();
            let mut person = Person::new(seed, tau_s);
            for _ in 0..(RUN_S / DT_S) as usize {
                let (twist, _) = limits.apply(shape(person.next()), false);
                c.step(&twist, DT_S);
            }
            c.reorientation_stops()
        })
        .sum()
}

/// Translation only, forwards and backwards, in any direction (a person pulling and
/// pushing without twisting).
fn translation(x: [f64; 3]) -> Twist2 {
    Twist2::new(0.3 * x[0], 0.3 * x[1], 0.0)
}

/// Walking forwards (0.25 m/s on average, never below 0.05 m/s) with sideways pulls and
/// turns: the doorway's kind of motion.
fn walking_forward(x: [f64; 3]) -> Twist2 {
    Twist2::new((0.25 + 0.1 * x[0]).max(0.05), 0.3 * x[1], 0.4 * x[2])
}

/// The paper's claim, as built: inside the zone a translation never needs a reorientation
/// stop, whatever its direction changes (the wheels' common line stays within ±42° of the
/// body x axis, far from the ±105° range edges). Without the zone the same pulls and pushes
/// (sideways crossings of 90°) cost stops: the count can fail.
#[test]
fn translations_inside_the_zone_never_stop_to_reorient() {
    for tau_s in [0.3, 1.0, 3.0] {
        let zoned = stops(
            &limits(Some(DEFAULT_ICR_ZONE_RATIO), Some(0.35)),
            tau_s,
            translation,
        );
        let free = stops(&limits(None, None), tau_s, translation);
        println!(
            "translation, tau {tau_s} s: {zoned} stops with the zone, {free} without \
             ({SEEDS} x {RUN_S} s)"
        );
        assert_eq!(zoned, 0, "tau {tau_s} s");
        assert!(free >= SEEDS, "tau {tau_s} s: {free}");
    }
}

/// Walking forwards with turns, the zone alone does not prevent stops (an ICR close to the
/// base swings the wheels towards their range edges); with the turning-radius limit the
/// ICR stays at least 0.35 m out and the stops fall to well under half of the unlimited
/// count. The 0.9 ratio keeps the clamped command off the paper's edge (`|ẏ| = |ẋ|`), where
/// measurably more stops happen.
#[test]
fn the_zone_and_the_radius_cut_reorientation_stops_walking_forward() {
    for tau_s in [1.0, 3.0] {
        let free = stops(&limits(None, None), tau_s, walking_forward);
        let zone = stops(
            &limits(Some(DEFAULT_ICR_ZONE_RATIO), None),
            tau_s,
            walking_forward,
        );
        let both = stops(
            &limits(Some(DEFAULT_ICR_ZONE_RATIO), Some(0.35)),
            tau_s,
            walking_forward,
        );
        let edge = stops(&limits(Some(0.999), Some(0.35)), tau_s, walking_forward);
        println!(
            "walking forward, tau {tau_s} s ({SEEDS} x {RUN_S} s): no limits {free}, zone \
             {zone}, zone + radius {both}, paper's edge (0.999) + radius {edge}"
        );
        assert!(free > 50, "{free}");
        assert!(2 * both < free, "{both} vs {free}");
        assert!(both < edge, "{both} vs {edge}");
    }
}

/// On the zone's edge a command is untouched; a hair beyond it, `ẏ` is clamped onto the edge
/// with `ẋ` kept, the speed not increased, and the clamp flagged. Backwards is the mirror.
#[test]
fn the_icr_zone_edge() {
    let l = limits(Some(DEFAULT_ICR_ZONE_RATIO), None);
    for x in [0.3, -0.3] {
        for side in [1.0, -1.0] {
            let on_edge = Twist2::new(x, side * 0.9 * x.abs(), 0.0);
            let (t, f) = l.apply(on_edge, false);
            assert_eq!(t, on_edge);
            assert!(!f.icr_zone);
            let beyond = Twist2::new(x, side * 0.9 * x.abs() * (1.0 + 1e-9), 0.0);
            let (t, f) = l.apply(beyond, false);
            assert!(f.icr_zone);
            assert_eq!(t.x_mps, x);
            assert_eq!(t.y_mps, side * 0.9 * x.abs());
            assert!(t.linear_speed_mps() <= beyond.linear_speed_mps());
        }
    }
    // Straight sideways: nothing at all (no direction inside the zone is near it).
    let (t, f) = l.apply(Twist2::new(0.0, 0.3, 0.0), false);
    assert_eq!(t, Twist2::ZERO);
    assert!(f.icr_zone);
}

/// On the turning-radius edge (`|θ̇| = v / r_min`) a command is untouched; beyond it the yaw
/// rate is cut to the edge, the translation kept. A rotation on the spot through the base's
/// entry point is exempt and stays a pure rotation.
#[test]
fn the_turning_radius_edge() {
    let l = limits(None, Some(0.35));
    let v = 0.14;
    let on_edge = Twist2::new(v, 0.0, v / 0.35);
    let (t, f) = l.apply(on_edge, false);
    assert_eq!(t, on_edge);
    assert!(!f.turning_radius);
    let (t, f) = l.apply(Twist2::new(v, 0.0, 1.001 * v / 0.35), false);
    assert!(f.turning_radius);
    assert_eq!((t.x_mps, t.y_mps), (v, 0.0));
    assert!((t.yaw_radps - v / 0.35).abs() < 1e-15);
    let (t, f) = l.apply_command(Twist2::new(0.0, 0.0, 0.3));
    assert_eq!(t, Twist2::new(0.0, 0.0, 0.3));
    assert!(!f.turning_radius);
}

proptest! {
    /// Whatever is asked, the limited command's ICR (at `v / |θ̇|` from the centre) is at
    /// least `r_min` out and its direction inside the zone: checked on the twist's own
    /// rigid-body motion, not on the clamp.
    #[test]
    fn every_limited_command_keeps_its_icr_out_and_its_direction_in(
        x in -1.0f64..1.0, y in -1.0f64..1.0, w in -2.0f64..2.0,
    ) {
        let l = limits(Some(DEFAULT_ICR_ZONE_RATIO), Some(0.35));
        let (t, _) = l.apply(Twist2::new(x, y, w), false);
        let v = t.linear_speed_mps();
        prop_assert!(v <= 0.45 + 1e-12);
        prop_assert!(t.yaw_radps.abs() <= 0.5 + 1e-12);
        if t.yaw_radps != 0.0 {
            // The ICR: the point of the plane the body turns about, `p = ẑ × v / θ̇`.
            let icr = [-t.y_mps / t.yaw_radps, t.x_mps / t.yaw_radps];
            prop_assert!(icr[0].hypot(icr[1]) >= 0.35 * (1.0 - 1e-12), "{t:?}");
        }
        if v > 0.0 {
            let direction = t.y_mps.atan2(t.x_mps.abs()).abs();
            prop_assert!(direction <= 0.9f64.atan() + 1e-12, "{t:?}");
        }
    }
}

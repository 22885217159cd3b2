use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

use approx::assert_abs_diff_eq;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;

fn p(x: f64, y: f64) -> Point2<f64> {
    Point2::new(x, y)
}

fn seg(a: (f64, f64), b: (f64, f64)) -> Segment {
    Segment::new(p(a.0, a.1), p(b.0, b.1))
}

fn irl1() -> Footprint {
    handguide_protocol::robot::RobotDescription::irl1()
        .base
        .footprint
}

// ----- segments --------------------------------------------------------------------------------

#[test]
fn point_segment_distance_hand_cases() {
    let s = seg((0.0, 0.0), (2.0, 0.0));
    assert_eq!(s.distance_to_point(p(1.0, 3.0)), 3.0); // above the interior
    assert_eq!(s.distance_to_point(p(-3.0, 4.0)), 5.0); // beyond a, 3-4-5
    assert_eq!(s.distance_to_point(p(5.0, -4.0)), 5.0); // beyond b
    assert_eq!(s.distance_to_point(p(1.5, 0.0)), 0.0); // on it
    let point = seg((1.0, 1.0), (1.0, 1.0));
    assert_eq!(point.distance_to_point(p(4.0, 5.0)), 5.0); // degenerate segment
    let diag = seg((0.0, 0.0), (1.0, 1.0));
    assert_abs_diff_eq!(
        diag.distance_to_point(p(1.0, 0.0)),
        0.5f64.sqrt(),
        epsilon = 1e-15
    );
}

#[test]
fn segment_segment_distance_hand_cases() {
    let base = seg((0.0, 0.0), (2.0, 0.0));
    let cases = [
        (seg((0.0, 1.0), (2.0, 1.0)), 1.0),           // parallel, above
        (seg((1.0, -1.0), (1.0, 1.0)), 0.0),          // crossing
        (seg((1.0, 0.0), (1.0, 1.0)), 0.0),           // T: endpoint on interior
        (seg((2.0, 0.0), (3.0, 5.0)), 0.0),           // shared endpoint
        (seg((3.0, 1.0), (4.0, 2.0)), 2.0f64.sqrt()), // endpoint to endpoint
        (seg((3.0, 0.0), (5.0, 0.0)), 1.0),           // collinear, disjoint
        (seg((1.0, 0.0), (5.0, 0.0)), 0.0),           // collinear, overlapping
        (seg((1.0, 0.5), (1.0, 3.0)), 0.5),           // endpoint above interior
        (seg((-1.0, 2.0), (3.0, 4.0)), 5f64.sqrt()),  // skew: (-1, 2) nearest to (0, 0)
        (seg((3.0, -1.0), (3.0, 1.0)), 1.0),          // vertical beyond b
        (seg((0.5, 0.25), (1.5, -0.25)), 0.0),        // shallow crossing
        (seg((-3.0, 4.0), (-3.0, 4.0)), 5.0),         // a point
    ];
    for (other, expected) in cases {
        let d = base.distance_to_segment(&other);
        assert_abs_diff_eq!(d, expected, epsilon = 1e-12);
        let back = other.distance_to_segment(&base);
        assert_abs_diff_eq!(back, expected, epsilon = 1e-12);
        let c = base.closest_to_segment(&other);
        assert_abs_diff_eq!((c.on_second - c.on_first).norm(), d, epsilon = 1e-12);
        assert!(base.distance_to_point(c.on_first) < 1e-12);
        assert!(other.distance_to_point(c.on_second) < 1e-12);
    }
    // Crossing point of the X.
    let x = seg((0.0, 0.0), (2.0, 2.0)).intersection(&seg((0.0, 2.0), (2.0, 0.0)));
    assert_eq!(x, Some(p(1.0, 1.0)));
}

#[test]
fn segment_distance_matches_dense_sampling() {
    // Sample each segment densely and take the (hand-checked) point-to-segment distance to
    // the other: the minimum over samples is within one step of the exact distance.
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let n = 1000;
    let sampled = |from: &Segment, to: &Segment| {
        (0..n)
            .map(|i| to.distance_to_point(from.at(i as f64 / (n - 1) as f64)))
            .fold(f64::INFINITY, f64::min)
    };
    let mut crossing = 0;
    for _ in 0..300 {
        let mut r = || p(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
        let (s1, s2) = (Segment::new(r(), r()), Segment::new(r(), r()));
        let exact = s1.distance_to_segment(&s2);
        let brute = sampled(&s1, &s2).min(sampled(&s2, &s1));
        let step = s1.length_m().max(s2.length_m()) / (n - 1) as f64;
        assert!(exact <= brute + 1e-12, "{s1:?} {s2:?}: {exact} > {brute}");
        assert!(brute - exact <= step, "{s1:?} {s2:?}: {exact} vs {brute}");
        crossing += usize::from(exact == 0.0);
    }
    assert!(crossing > 20, "only {crossing} crossing pairs");
}

// ----- footprint -------------------------------------------------------------------------------

#[test]
fn footprint_corners_follow_the_pose() {
    let fp = irl1();
    let poly = ConvexPolygon::footprint_at(&fp, &Pose2::new(1.0, 2.0, FRAC_PI_2));
    // Body (x_max, y_max) = front-left (0.31, 0.30) maps to (1 - 0.30, 2 + 0.31).
    let v = poly.vertices()[2];
    assert_abs_diff_eq!(v.x, 0.70, epsilon = 1e-12);
    assert_abs_diff_eq!(v.y, 2.31, epsilon = 1e-12);
    assert!(poly.contains(p(1.0, 2.0)));
    assert!(poly.contains(p(1.29, 2.30)));
    assert!(!poly.contains(p(1.31, 2.0)));
    let pose = Pose2::new(-0.3, 0.7, 2.1);
    let q = p(0.4, -1.2);
    let back = pose.body_from_world(pose.world_from_body(q));
    assert_abs_diff_eq!((back - q).norm(), 0.0, epsilon = 1e-15);
}

#[test]
fn footprint_against_a_single_wall() {
    let fp = irl1(); // x in [-0.31, 0.31], y in [-0.30, 0.30]
    let mut world = World::empty("wall");
    world.add_wall("east", p(1.0, -5.0), p(1.0, 5.0));
    let c = world.footprint_clearance(&fp, &Pose2::new(0.0, 0.0, 0.0));
    assert_abs_diff_eq!(c.distance_m, 1.0 - 0.31, epsilon = 1e-12);
    assert_eq!(c.wall, Some(0));
    assert_abs_diff_eq!(c.robot_point.x, 0.31, epsilon = 1e-12);
    assert_abs_diff_eq!(c.wall_point.x, 1.0, epsilon = 1e-12);
    // Turned 90 degrees, the side (0.30) faces the wall.
    let c = world.footprint_clearance(&fp, &Pose2::new(0.0, 0.0, FRAC_PI_2));
    assert_abs_diff_eq!(c.distance_m, 0.70, epsilon = 1e-12);
    // Overlapping and straddling are collisions, 0.1 mm short is not.
    assert!(world.footprint_collides(&fp, &Pose2::new(0.7, 0.0, 0.0)));
    assert!(world.footprint_collides(&fp, &Pose2::new(1.2, 0.0, 0.0)));
    assert!(!world.footprint_collides(&fp, &Pose2::new(0.6899, 0.0, 0.0)));
    // Touching exactly (representable numbers) counts as a collision.
    let square = Footprint {
        x_min_m: -0.5,
        x_max_m: 0.5,
        y_min_m: -0.5,
        y_max_m: 0.5,
    };
    assert!(world.footprint_collides(&square, &Pose2::new(0.5, 0.0, 0.0)));
    assert!(world.footprint_collides(&square, &Pose2::new(1.5, 5.5, 0.0))); // corner on end
    assert_eq!(
        world
            .footprint_clearance(&square, &Pose2::new(0.0, 5.5, 0.0))
            .distance_m,
        0.5
    );
}

#[test]
fn rotated_footprint_collision_cases() {
    let fp = irl1();
    // At 45 degrees the corner (0.31, -0.30) reaches x = 0.61 / sqrt 2 = 0.431335.
    let reach = 0.61 / 2f64.sqrt();
    let pose = Pose2::new(0.0, 0.0, FRAC_PI_4);
    for (wall_x, expected) in [(0.44, 0.44 - reach), (0.5, 0.5 - reach), (0.43, 0.0)] {
        let mut world = World::empty("w");
        world.add_wall("w", p(wall_x, -2.0), p(wall_x, 2.0));
        let c = world.footprint_clearance(&fp, &pose);
        assert_abs_diff_eq!(c.distance_m, expected, epsilon = 1e-12);
    }
    // A short wall entirely inside the rotated footprint: no edge crossing, still a collision.
    let mut world = World::empty("inside");
    world.add_wall("stub", p(0.05, 0.05), p(0.1, -0.1));
    assert!(world.footprint_collides(&fp, &Pose2::new(0.0, 0.0, 1.0)));
    // A wall that slips between two rotated corners: near the origin along the diagonal
    // direction of a corner, just outside the corner.
    let corner = Pose2::new(0.0, 0.0, 0.3).world_from_body(p(0.31, 0.30));
    let dir = corner.coords.normalize();
    let normal = nalgebra::Vector2::new(-dir.y, dir.x);
    let mid = corner + dir * 0.01;
    let mut world = World::empty("tangent");
    world.add_wall("t", mid - normal, mid + normal);
    let c = world.footprint_clearance(&fp, &Pose2::new(0.0, 0.0, 0.3));
    assert_abs_diff_eq!(c.distance_m, 0.01, epsilon = 1e-12);
    assert_abs_diff_eq!((c.robot_point - corner).norm(), 0.0, epsilon = 1e-12);
}

// ----- doorway ---------------------------------------------------------------------------------

#[test]
fn doorway_file_loads_with_the_paper_dimensions() {
    let world = World::doorway();
    let from_disk =
        World::load(concat!(env!("CARGO_MANIFEST_DIR"), "/worlds/doorway.toml")).unwrap();
    assert_eq!(world, from_disk);
    assert_eq!(world.name, "doorway");
    assert_eq!(world.walls.len(), 6 + 3 * 4);
    for name in ["start", "door", "room_centre", "return"] {
        assert!(world.pose(name).is_some(), "{name}");
    }
    // Hallway 2 m wide: the south wall at y = 0, the door wall's hallway face at y = 2.
    let start = world.pose("start").unwrap();
    assert_abs_diff_eq!(
        world.point_clearance(start.position()).distance_m,
        1.0,
        epsilon = 1e-12
    );
    assert_abs_diff_eq!(start.yaw_rad, FRAC_PI_2); // facing the door (+y)
    // Door 90 cm: the jambs' distance across.
    let jamb = |name: &str| {
        world
            .walls
            .iter()
            .filter(|w| w.name.starts_with(name))
            .map(|w| w.segment.distance_to_point(p(0.0, 2.05)))
            .fold(f64::INFINITY, f64::min)
    };
    assert_abs_diff_eq!(
        jamb("door_wall_west") + jamb("door_wall_east"),
        0.90,
        epsilon = 1e-12
    );
    let goal = world.region("goal").unwrap();
    assert!(goal.contains(p(0.0, 4.1)) && !goal.contains(start.position()));
    let ret = world.region("return_goal").unwrap();
    assert!(ret.contains(start.position()));
    assert!(world.path("guide").unwrap().length_m() > 6.0);
}

#[test]
fn irl1_centred_in_the_door_has_15_cm_each_side() {
    let world = World::doorway();
    let fp = irl1();
    let door = world.pose("door").unwrap();
    let c = world.footprint_clearance(&fp, &door);
    assert_abs_diff_eq!(c.distance_m, 0.15, epsilon = 1e-9);
    assert!(world.walls[c.wall.unwrap()].name.starts_with("door_wall"));
    // Both sides: shifting the robot 1 cm either way leaves 14 cm.
    for dx in [-0.01, 0.01] {
        let pose = Pose2::new(door.x_m + dx, door.y_m, door.yaw_rad);
        assert_abs_diff_eq!(
            world.footprint_clearance(&fp, &pose).distance_m,
            0.14,
            epsilon = 1e-9
        );
    }
    // Through the door sideways the 62 cm length spans it: 14 cm each side.
    let sideways = Pose2::new(0.0, 2.05, 0.0);
    assert_abs_diff_eq!(
        world.footprint_clearance(&fp, &sideways).distance_m,
        0.14,
        epsilon = 1e-9
    );
    // 16 cm off centre it hits the jamb.
    assert!(world.footprint_collides(&fp, &Pose2::new(0.16, 2.05, FRAC_PI_2)));
    // Yawed by 0.2 rad in the door: the jamb corner (0.45, 2.0) is nearest the right side,
    // at 0.45 cos 0.2 - 0.05 sin 0.2 - 0.30 (hand-computed in the body frame).
    let yawed = Pose2::new(0.0, 2.05, FRAC_PI_2 + 0.2);
    let expected = 0.45 * 0.2f64.cos() - 0.05 * 0.2f64.sin() - 0.30;
    let c = world.footprint_clearance(&fp, &yawed);
    assert_abs_diff_eq!(c.distance_m, expected, epsilon = 1e-12);
    assert_abs_diff_eq!((c.wall_point - p(0.45, 2.0)).norm(), 0.0, epsilon = 1e-12);
}

#[test]
fn doorway_poses_are_clear_of_the_walls() {
    let world = World::doorway();
    let fp = irl1();
    for (name, pose) in &world.poses {
        let c = world.footprint_clearance(&fp, pose);
        assert!(c.distance_m >= 0.15 - 1e-9, "{name}: {c:?}");
    }
    // Its guide path: `shipped_worlds_load_and_their_guide_paths_are_collision_free`.
}

/// Distance from a body-frame point to the footprint rectangle: an independent formula.
fn rect_distance(fp: &Footprint, q: Point2<f64>) -> f64 {
    let dx = (fp.x_min_m - q.x).max(0.0).max(q.x - fp.x_max_m);
    let dy = (fp.y_min_m - q.y).max(0.0).max(q.y - fp.y_max_m);
    dx.hypot(dy)
}

#[test]
fn clearance_matches_brute_force_on_random_poses() {
    let world = World::doorway();
    let fp = irl1();
    let h = 0.002; // sampling step along the walls
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let (mut collisions, mut free) = (0, 0);
    for _ in 0..120 {
        let pose = Pose2::new(
            rng.random_range(-2.5..2.5),
            rng.random_range(-0.3..4.0),
            rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
        );
        let mut brute = f64::INFINITY;
        for w in &world.walls {
            let n = (w.segment.length_m() / h).ceil() as usize;
            for k in 0..=n {
                let q = pose.body_from_world(w.segment.at(k as f64 / n as f64));
                brute = brute.min(rect_distance(&fp, q));
            }
        }
        let exact = world.footprint_clearance(&fp, &pose).distance_m;
        assert!(
            exact <= brute + 1e-12,
            "{pose:?}: exact {exact} > sampled {brute}"
        );
        assert!(
            brute - exact <= h,
            "{pose:?}: exact {exact}, sampled {brute}"
        );
        if exact == 0.0 {
            collisions += 1;
        } else {
            free += 1;
        }
    }
    assert!(
        collisions > 10 && free > 10,
        "{collisions} colliding, {free} free poses"
    );
}

// ----- points and circles ----------------------------------------------------------------------

#[test]
fn circles_and_points_attached_to_the_robot() {
    let world = World::doorway();
    // Grippers 0.5 m ahead of the base centre, 0.2 m to each side, 4 cm radius. At the
    // start pose they are at (-+0.2, 1.5), facing the door: nearest are the jambs' hallway
    // corners (+-0.45, 2.0).
    let grippers = [
        BodyCircle {
            x_m: 0.5,
            y_m: 0.2,
            radius_m: 0.04,
        },
        BodyCircle {
            x_m: 0.5,
            y_m: -0.2,
            radius_m: 0.04,
        },
    ];
    let start = world.pose("start").unwrap();
    let c = world.body_circles_clearance(&start, &grippers);
    assert_abs_diff_eq!(c.distance_m, 0.25f64.hypot(0.5) - 0.04, epsilon = 1e-12);
    assert_abs_diff_eq!(c.wall_point.y, 2.0, epsilon = 1e-12);
    assert_abs_diff_eq!(c.wall_point.x.abs(), 0.45, epsilon = 1e-12);
    // Centred in the door the grippers are already in the room, at (+-0.2, 2.55): the
    // nearest walls are the jambs' room-side corners (+-0.45, 2.1).
    let door = world.pose("door").unwrap();
    let c = world.body_circles_clearance(&door, &grippers);
    assert_abs_diff_eq!(c.distance_m, 0.25f64.hypot(0.45) - 0.04, epsilon = 1e-12);
    // Whole robot: the chassis is nearer.
    let fp = irl1();
    assert_abs_diff_eq!(
        world.robot_clearance(&fp, &door, &grippers).distance_m,
        0.15,
        epsilon = 1e-9
    );
    // A circle overlapping a wall has clearance 0; a point on a wall too.
    assert_eq!(world.circle_clearance(p(0.0, 0.1), 0.2).distance_m, 0.0);
    assert_eq!(world.point_clearance(p(1.0, 0.0)).distance_m, 0.0);
    // No walls: infinite.
    assert!(
        World::empty("e")
            .point_clearance(p(0.0, 0.0))
            .distance_m
            .is_infinite()
    );
}

// ----- file format -----------------------------------------------------------------------------

fn field_of(text: &str) -> String {
    match World::from_toml_str(text) {
        Err(WorldError::Invalid { field, .. }) => field,
        other => panic!("expected Invalid, got {other:?}"),
    }
}

#[test]
fn invalid_values_name_their_field() {
    let wall = |from: &str, to: &str| {
        format!("name = \"w\"\n[[walls]]\nname = \"a\"\nfrom_m = {from}\nto_m = {to}\n")
    };
    assert_eq!(field_of(&wall("[0.0, 0.0]", "[0.0, 0.0]")), "walls[0].to_m");
    assert_eq!(
        field_of(&wall("[0.0, nan]", "[1.0, 0.0]")),
        "walls[0].from_m"
    );
    let dup = format!(
        "{}[[boxes]]\nname = \"a\"\ncenter_m = [0.0, 0.0]\nsize_m = [1.0, 1.0]\n",
        wall("[0.0, 0.0]", "[1.0, 0.0]")
    );
    assert_eq!(field_of(&dup), "boxes[0].name");
    assert_eq!(
        field_of(
            "name = \"w\"\n[[boxes]]\nname = \"b\"\ncenter_m = [0.0, 0.0]\nsize_m = [1.0, 0.0]\n"
        ),
        "boxes[0].size_m"
    );
    assert_eq!(
        field_of(
            "name = \"w\"\n[regions.goal]\nkind = \"circle\"\ncenter_m = [0.0, 0.0]\nradius_m = -1.0\n"
        ),
        "regions.goal.radius_m"
    );
    assert_eq!(
        field_of(
            "name = \"w\"\n[regions.g]\nkind = \"box\"\nmin_m = [0.0, 0.0]\nmax_m = [1.0, 0.0]\n"
        ),
        "regions.g.max_m"
    );
    assert_eq!(
        field_of("name = \"w\"\n[poses.start]\nx_m = 0.0\ny_m = inf\nyaw_rad = 0.0\n"),
        "poses.start.y_m"
    );
    assert_eq!(
        field_of("name = \"w\"\n[paths.guide]\nwaypoints_m = [[0.0, 0.0], [1.0, nan]]\n"),
        "paths.guide.waypoints_m[1]"
    );
    assert_eq!(
        field_of("name = \"w\"\n[paths.guide]\nwaypoints_m = [[0.0, 0.0]]\n"),
        "paths.guide.waypoints_m"
    );
    assert_eq!(field_of("name = \"\"\n"), "name");
}

#[test]
fn unknown_or_missing_keys_are_parse_errors_naming_the_key() {
    let e = World::from_toml_str(
        "name = \"w\"\n[[walls]]\nname = \"a\"\nfrom_m = [0.0, 0.0]\nto = [1.0, 0.0]\n",
    )
    .unwrap_err();
    assert!(
        matches!(&e, WorldError::Parse(m) if m.contains("to")),
        "{e}"
    );
    let e = World::from_toml_str("name = \"w\"\n[regions.g]\nkind = \"triangle\"\n").unwrap_err();
    assert!(
        matches!(&e, WorldError::Parse(m) if m.contains("triangle")),
        "{e}"
    );
    let e = World::from_toml_str("walls = []\n").unwrap_err();
    assert!(
        matches!(&e, WorldError::Parse(m) if m.contains("name")),
        "{e}"
    );
    let e = World::load("/nonexistent/world.toml").unwrap_err();
    assert!(e.to_string().contains("/nonexistent/world.toml"));
}

#[test]
fn oriented_boxes_become_four_walls() {
    let mut world = World::empty("b");
    world.add_box(BoxSpec {
        name: "crate".into(),
        center_m: [0.0, 0.0],
        size_m: [2.0, 1.0],
        yaw_rad: FRAC_PI_2,
    });
    assert_eq!(world.walls.len(), 4);
    assert_eq!(world.walls[3].name, "crate[3]");
    // Rotated 90 degrees: 1 m wide along x, 2 m along y.
    assert_abs_diff_eq!(
        world.point_clearance(p(2.0, 0.0)).distance_m,
        1.5,
        epsilon = 1e-12
    );
    assert_abs_diff_eq!(
        world.point_clearance(p(0.0, 3.0)).distance_m,
        2.0,
        epsilon = 1e-12
    );
    // Inside the box, the clearance is the distance to its outline (a box is its edges).
    assert_abs_diff_eq!(
        world.point_clearance(p(0.0, 0.0)).distance_m,
        0.5,
        epsilon = 1e-12
    );
}

/// Every shipped world loads, has what a study needs (a `start` pose, a `guide` path from
/// it, a `goal` region the path enters) and lets the chassis follow its guide path, heading
/// along each leg (kinks and all), with at least 1 cm to spare. The tightest is the U-turn's
/// semicircle (1.6 cm: turning at the 0.35 m minimum radius about the corridor's axis, the
/// rear corner sweeps 0.72 m from it in a corridor 0.75 m to each side); then the 75 cm door
/// (7.5 cm a side).
#[test]
fn shipped_worlds_load_and_their_guide_paths_are_collision_free() {
    let fp = irl1();
    for (name, _) in SHIPPED_WORLDS {
        let world = World::shipped(name).unwrap();
        assert_eq!(world.name, *name);
        let start = world.pose("start").unwrap();
        let pts: Vec<_> = world.path("guide").unwrap().points().collect();
        assert!((pts[0] - start.position()).norm() < 1e-9, "{name}");
        let goal = world.region("goal").unwrap();
        let mut entered_goal = false;
        for leg in pts.windows(2) {
            let d = leg[1] - leg[0];
            let yaw = d.y.atan2(d.x);
            let steps = (d.norm() / 0.02).ceil() as usize;
            for k in 0..=steps {
                let at = leg[0] + d * (k as f64 / steps as f64);
                entered_goal |= goal.contains(at);
                let pose = Pose2::new(at.x, at.y, yaw);
                let c = world.footprint_clearance(&fp, &pose);
                assert!(c.distance_m >= 0.01, "{name} at {pose:?}: {c:?}");
            }
        }
        assert!(entered_goal, "{name}: the guide path never enters `goal`");
    }
    assert!(World::shipped("no-such-world").is_none());
}

// ----- the broad phase -------------------------------------------------------------------------

#[test]
fn the_broad_phase_returns_what_measuring_every_wall_returns() {
    // A world of random walls (some crossing, some parallel, some of zero length, some
    // touching at a shared end) and random rectangles and discs among them, some touching or
    // overlapping walls: the nearest wall, its distance and both points must be exactly the
    // exhaustive search's, the first nearest wall on ties included.
    let mut rng = ChaCha8Rng::seed_from_u64(29);
    let mut world = World::empty("random");
    let mut last = p(0.0, 0.0);
    for i in 0..40 {
        let a = if i % 7 == 3 {
            last
        } else {
            p(rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0))
        };
        let b = match i % 9 {
            0 => a,
            1 => p(a.x + 2.0, a.y),
            _ => p(rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0)),
        };
        world.add_wall(format!("w{i}"), a, b);
        last = b;
    }
    let exhaustive_polygon = |poly: &ConvexPolygon| {
        world
            .walls
            .iter()
            .enumerate()
            .map(|(i, w)| (i, poly.closest_to_segment(&w.segment)))
            .fold(None, |best: Option<(usize, Closest)>, (i, c)| match best {
                Some((_, b)) if c.distance_m >= b.distance_m => best,
                _ => Some((i, c)),
            })
    };
    let mut pruned = 0;
    for k in 0..3000 {
        let centre = p(rng.random_range(-6.0..6.0), rng.random_range(-6.0..6.0));
        if k % 2 == 0 {
            let size = [rng.random_range(0.0..1.5), rng.random_range(0.0..1.0)];
            let poly = ConvexPolygon::rectangle(centre, size, rng.random_range(-3.2..3.2));
            let got = world.polygon_clearance(&poly);
            let (i, c) = exhaustive_polygon(&poly).unwrap();
            assert_eq!(got.wall, Some(i), "{poly:?}");
            assert_eq!(got.distance_m, c.distance_m);
            assert_eq!((got.robot_point, got.wall_point), (c.on_first, c.on_second));
            let boxes = poly.bounds();
            pruned += world
                .walls
                .iter()
                .filter(|w| {
                    cannot_be_nearer(boxes.distance_squared(&w.segment.bounds()), 0.0, &got)
                })
                .count();
        } else {
            let radius = if k % 10 == 1 {
                0.0
            } else {
                rng.random_range(0.0..0.5)
            };
            let got = world.circle_clearance(centre, radius);
            let (i, d) = world
                .walls
                .iter()
                .map(|w| ((w.segment.closest_point(centre) - centre).norm() - radius).max(0.0))
                .enumerate()
                .fold((usize::MAX, f64::INFINITY), |(bi, bd), (i, d)| {
                    if d < bd { (i, d) } else { (bi, bd) }
                });
            assert_eq!(got.wall, Some(i), "{centre} {radius}");
            assert_eq!(got.distance_m, d);
            assert_eq!(got.wall_point, world.walls[i].segment.closest_point(centre));
        }
    }
    // The broad phase did skip walls (it would pass trivially if it never did).
    assert!(pruned > 1500 * 20, "{pruned}");
}

#[test]
fn carrying_the_nearest_so_far_returns_what_measuring_every_disc_and_wall_returns() {
    // Random walls, then discs on a robot at random poses (some overlapping walls, several at
    // once, so that ties at 0 occur) and a starting clearance (a chassis's, sometimes nearer
    // than every disc, sometimes a tie with one): the result must be the exhaustive search's,
    // the first disc and wall at the smallest distance, the start on ties; and a polygon
    // likewise.
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let mut world = World::empty("random");
    for i in 0..30 {
        let a = p(rng.random_range(-4.0..4.0), rng.random_range(-4.0..4.0));
        let b = p(rng.random_range(-4.0..4.0), rng.random_range(-4.0..4.0));
        world.add_wall(format!("w{i}"), a, b);
    }
    let (mut ties_kept, mut start_kept, mut disc_won, mut touching) = (0, 0, 0, 0);
    for k in 0..2000 {
        let pose = Pose2::new(
            rng.random_range(-4.0..4.0),
            rng.random_range(-4.0..4.0),
            rng.random_range(-3.2..3.2),
        );
        let circles: Vec<BodyCircle> = (0..6)
            .map(|_| BodyCircle {
                x_m: rng.random_range(-0.6..0.6),
                y_m: rng.random_range(-0.5..0.5),
                radius_m: rng.random_range(0.0..0.4),
            })
            .collect();
        // Every (disc, wall) pair, in order.
        let pairs: Vec<Clearance> = circles
            .iter()
            .flat_map(|c| {
                let centre = pose.world_from_body(p(c.x_m, c.y_m));
                world.walls.iter().enumerate().map(move |(i, w)| {
                    let on_wall = w.segment.closest_point(centre);
                    let d = (on_wall - centre).norm();
                    Clearance {
                        distance_m: (d - c.radius_m).max(0.0),
                        wall: Some(i),
                        robot_point: centre,
                        wall_point: on_wall,
                    }
                })
            })
            .collect();
        let best = pairs
            .iter()
            .copied()
            .fold(None, |b: Option<Clearance>, c| match b {
                Some(b) if c.distance_m >= b.distance_m => Some(b),
                _ => Some(c),
            })
            .unwrap();
        // The start: nearer than every disc, equal to the best, or farther.
        let start_m = match k % 3 {
            0 => best.distance_m * 0.5,
            1 => best.distance_m,
            _ => best.distance_m + rng.random_range(0.0..1.0),
        };
        let start = Clearance {
            distance_m: start_m,
            wall: None,
            robot_point: p(0.0, 0.0),
            wall_point: p(0.0, 0.0),
        };
        let got = world.body_circles_clearance_nearer(&pose, &circles, start);
        if best.distance_m < start_m {
            disc_won += 1;
            touching += usize::from(pairs.iter().filter(|c| c.distance_m == 0.0).count() > 1);
            assert_eq!(got.wall, best.wall, "{pose:?}");
            assert_eq!(got.distance_m, best.distance_m);
            assert_eq!(got.wall_point, best.wall_point);
        } else {
            assert_eq!(got, start, "{pose:?}");
            start_kept += 1;
            ties_kept += usize::from(best.distance_m == start_m);
        }
        // Without a start, the plain search.
        let plain = world.body_circles_clearance(&pose, &circles);
        assert_eq!((plain.wall, plain.distance_m), (best.wall, best.distance_m));
        // A polygon carried the same way.
        let poly = ConvexPolygon::rectangle(pose.position(), [0.6, 0.5], pose.yaw_rad);
        let alone = world.polygon_clearance(&poly);
        let carried = world.polygon_clearance_nearer(&poly, start);
        assert_eq!(carried, start.nearer(alone));
    }
    assert!(disc_won > 100 && start_kept > 1000 && ties_kept > 500);
    // Some poses had several discs on walls at once, the first of them the answer.
    assert!(touching > 0);
}

#[test]
fn the_free_width_across_a_line_is_wall_to_wall() {
    let w = World::doorway();
    // In the 90 cm door (its jambs at x = ±0.45, 10 cm deep), walking into the room.
    assert_abs_diff_eq!(
        w.free_width_m(p(0.0, 2.05), FRAC_PI_2),
        0.9,
        epsilon = 1e-12
    );
    assert_abs_diff_eq!(
        w.free_width_m(p(0.2, 2.05), -FRAC_PI_2),
        0.9,
        epsilon = 1e-12
    );
    // Across the 2 m hallway, walking along it, away from the door.
    assert_abs_diff_eq!(w.free_width_m(p(-1.0, 0.7), 0.0), 2.0, epsilon = 1e-12);
    // Below the door, across the hallway: the door opens onto the room, 4 m on, beyond the
    // 3 m the person looks.
    assert_eq!(w.free_width_m(p(0.0, 1.0), 0.0), f64::INFINITY);
    // Nothing in an empty world; a diagonal line in a 1 m square box is √2 corner to corner
    // (the corners count as wall).
    assert_eq!(
        World::empty("e").free_width_m(p(0.0, 0.0), 0.3),
        f64::INFINITY
    );
    let mut square = World::empty("square");
    square.add_box(BoxSpec {
        name: "b".into(),
        center_m: [0.0, 0.0],
        size_m: [1.0, 1.0],
        yaw_rad: 0.0,
    });
    assert_abs_diff_eq!(
        square.free_width_m(p(0.0, 0.0), FRAC_PI_4),
        2f64.sqrt(),
        epsilon = 1e-12
    );
}

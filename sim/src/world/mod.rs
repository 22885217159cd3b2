//! 2D world geometry: walls as line segments, the robot's footprint at a pose, collision and
//! clearance, and the paper's doorway world.
//!
//! Everything is exact plane geometry (no grid): the footprint is the convex rectangle of
//! [`Footprint`] moved to a [`Pose2`]; it collides with a wall when the filled rectangle and
//! the wall segment share a point (touching counts); its clearance is the distance from the
//! filled rectangle to the nearest wall, 0 when colliding.
//!
//! # World file format (TOML)
//!
//! World frame: x, y in metres, yaw in radians counter-clockwise from +x. Points are
//! two-element arrays `[x, y]`. Unknown keys are errors; every table is optional except
//! `name`.
//!
//! ```toml
//! name = "doorway"                 # required, non-empty
//! description = "free text"        # optional
//!
//! [[walls]]                        # a wall segment (any number)
//! name = "hallway_south"           # required, unique among walls and boxes
//! from_m = [-4.0, 0.0]
//! to_m = [4.0, 0.0]                # must differ from from_m
//!
//! [[boxes]]                        # a solid rectangle, becomes its 4 edges as walls
//! name = "table"                   #   named "table[0]".."table[3]"
//! center_m = [1.4, 5.6]
//! size_m = [0.8, 0.6]              # full extents along the box's own x and y, > 0
//! yaw_rad = 0.0                    # optional, default 0 (axis-aligned)
//!
//! [poses.start]                    # named poses (any names): x_m, y_m, yaw_rad
//! x_m = 0.0
//! y_m = 1.0
//! yaw_rad = 1.5707963267948966
//!
//! [regions.goal]                   # named regions: a circle ...
//! kind = "circle"
//! center_m = [0.0, 4.1]
//! radius_m = 0.5                   # > 0
//!
//! [regions.return_goal]            # ... or an axis-aligned box
//! kind = "box"
//! min_m = [-0.5, 0.6]
//! max_m = [0.5, 1.4]               # each coordinate > min_m's
//!
//! [paths.guide]                    # named polylines, at least 2 waypoints
//! waypoints_m = [[0.0, 1.0], [0.0, 2.05]]
//! ```
//!
//! [`World::from_toml_str`] parses, then validates: all numbers finite, sizes and radii
//! positive, names non-empty and unique. A bad value gives [`WorldError::Invalid`] naming the
//! field (`walls[2].to_m`, `regions.goal.radius_m`, `paths.guide.waypoints_m[3]`); a
//! malformed file, missing or unknown key gives [`WorldError::Parse`] with the TOML parser's
//! message (which names the key).
//!
//! The doorway world of the paper (section IV, Fig. 5) ships as `sim/worlds/doorway.toml`
//! and is compiled in: [`World::doorway`].

mod file;
mod geometry;
#[cfg(test)]
mod tests;

use std::collections::BTreeMap;
use std::path::Path as FsPath;

use handguide_protocol::robot::Footprint;
use nalgebra::{Point2, Vector2};
use serde::{Deserialize, Serialize};

pub use file::{BoxSpec, WallSpec, WorldError, WorldFile};
use geometry::Bounds;
pub use geometry::{Closest, ConvexPolygon, Pose2, Segment};

/// The text of `sim/worlds/doorway.toml`.
pub const DOORWAY_TOML: &str = include_str!("../../worlds/doorway.toml");

/// The worlds shipped in `sim/worlds/` and compiled in, by name: the paper's doorway and the
/// study's worlds (docs/STUDY.md): the doorway with 75, 80 and 100 cm doors, a 1.2 m
/// L-shaped corridor, a U-turn at the end of a 1.5 m corridor and a cluttered room.
pub const SHIPPED_WORLDS: &[(&str, &str)] = &[
    ("doorway", DOORWAY_TOML),
    ("door-75", include_str!("../../worlds/door-75.toml")),
    ("door-80", include_str!("../../worlds/door-80.toml")),
    ("door-100", include_str!("../../worlds/door-100.toml")),
    ("l-corridor", include_str!("../../worlds/l-corridor.toml")),
    ("u-turn", include_str!("../../worlds/u-turn.toml")),
    ("clutter", include_str!("../../worlds/clutter.toml")),
];

/// One wall segment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Wall {
    /// Name from the file (`table[2]` for the third edge of box `table`).
    pub name: String,
    /// Where it is.
    pub segment: Segment,
}

/// A named area of the world (goals).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Region {
    /// A disc.
    Circle {
        /// Centre.
        center_m: [f64; 2],
        /// Radius.
        radius_m: f64,
    },
    /// An axis-aligned rectangle.
    Box {
        /// Lower-left corner.
        min_m: [f64; 2],
        /// Upper-right corner.
        max_m: [f64; 2],
    },
}

impl Region {
    /// True when `p` is inside or on the boundary.
    pub fn contains(&self, p: Point2<f64>) -> bool {
        match *self {
            Region::Circle { center_m, radius_m } => {
                (p - Point2::from(center_m)).norm() <= radius_m
            }
            Region::Box { min_m, max_m } => {
                (min_m[0]..=max_m[0]).contains(&p.x) && (min_m[1]..=max_m[1]).contains(&p.y)
            }
        }
    }

    /// Its centre.
    pub fn center(&self) -> Point2<f64> {
        match *self {
            Region::Circle { center_m, .. } => Point2::from(center_m),
            Region::Box { min_m, max_m } => {
                Point2::new((min_m[0] + max_m[0]) / 2.0, (min_m[1] + max_m[1]) / 2.0)
            }
        }
    }
}

/// A named polyline (a guide path).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Path {
    /// The points in order.
    pub waypoints_m: Vec<[f64; 2]>,
}

impl Path {
    /// The waypoints as points.
    pub fn points(&self) -> impl Iterator<Item = Point2<f64>> + '_ {
        self.waypoints_m.iter().map(|&p| Point2::from(p))
    }

    /// Total length of the polyline.
    pub fn length_m(&self) -> f64 {
        self.waypoints_m
            .windows(2)
            .map(|w| (Point2::from(w[1]) - Point2::from(w[0])).norm())
            .sum()
    }
}

/// A disc attached to the robot, in the body frame: a gripper, an elbow, a wheel's contact
/// point (radius 0 for a bare point).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BodyCircle {
    /// Centre, forward of the base centre.
    pub x_m: f64,
    /// Centre, left of the base centre.
    pub y_m: f64,
    /// Radius (0 for a point).
    pub radius_m: f64,
}

/// How far something is from the nearest wall.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Clearance {
    /// Distance to the nearest wall, 0 when touching or overlapping one, infinite in a world
    /// without walls.
    pub distance_m: f64,
    /// Index into [`World::walls`] of the nearest wall.
    pub wall: Option<usize>,
    /// The point of the robot (or circle) nearest to that wall.
    pub robot_point: Point2<f64>,
    /// The point of the wall nearest to the robot.
    pub wall_point: Point2<f64>,
}

impl Clearance {
    /// True when the distance is zero.
    pub fn is_collision(&self) -> bool {
        self.distance_m <= 0.0
    }

    fn none(at: Point2<f64>) -> Self {
        Clearance {
            distance_m: f64::INFINITY,
            wall: None,
            robot_point: at,
            wall_point: at,
        }
    }

    /// The nearer of two clearances.
    pub fn nearer(self, other: Clearance) -> Clearance {
        if other.distance_m < self.distance_m {
            other
        } else {
            self
        }
    }
}

/// How far to each side [`World::free_width_m`] looks for a wall.
pub const FREE_WIDTH_REACH_M: f64 = 3.0;

/// Rounding allowance of the broad phase: a wall whose bounding box is further than the
/// nearest wall so far by more than this is skipped. The exact distance is computed in
/// floating point and may come out a few ulps below its box's; with this margin a skipped
/// wall could never have been the nearer one, so a query returns what measuring every wall
/// returns, bit for bit.
const BROAD_PHASE_MARGIN_M: f64 = 1e-9;

/// True when a wall whose box is `box_distance_squared` (m²) from the query's cannot be
/// strictly nearer than `nearest`, for a query that reaches `reach_m` beyond its box (a
/// disc's radius).
fn cannot_be_nearer(box_distance_squared: f64, reach_m: f64, nearest: &Clearance) -> bool {
    let bound = nearest.distance_m + reach_m + BROAD_PHASE_MARGIN_M;
    bound.is_finite() && box_distance_squared > bound * bound
}

/// A validated world: walls (boxes already turned into their edges), named poses, regions
/// and paths.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct World {
    /// Name from the file.
    pub name: String,
    /// Free text.
    pub description: String,
    /// Every wall segment: the file's walls in order, then each box's four edges.
    pub walls: Vec<Wall>,
    /// The boxes as given (for drawing them filled).
    pub boxes: Vec<BoxSpec>,
    /// Named poses (`start`, ...).
    pub poses: BTreeMap<String, Pose2>,
    /// Named regions (`goal`, `return_goal`, ...).
    pub regions: BTreeMap<String, Region>,
    /// Named paths (`guide`, ...).
    pub paths: BTreeMap<String, Path>,
}

impl World {
    /// An empty world (no walls) to build in code.
    pub fn empty(name: impl Into<String>) -> Self {
        World {
            name: name.into(),
            description: String::new(),
            walls: Vec::new(),
            boxes: Vec::new(),
            poses: BTreeMap::new(),
            regions: BTreeMap::new(),
            paths: BTreeMap::new(),
        }
    }

    /// Adds a wall segment.
    pub fn add_wall(&mut self, name: impl Into<String>, a: Point2<f64>, b: Point2<f64>) {
        self.walls.push(Wall {
            name: name.into(),
            segment: Segment::new(a, b),
        });
    }

    /// Adds a box: its four edges become walls `name[0]`..`name[3]`.
    pub fn add_box(&mut self, spec: BoxSpec) {
        let poly = spec.polygon();
        for (k, edge) in poly.edges().enumerate() {
            self.walls.push(Wall {
                name: format!("{}[{k}]", spec.name),
                segment: edge,
            });
        }
        self.boxes.push(spec);
    }

    /// Reads, parses and validates a world file.
    pub fn load(path: impl AsRef<FsPath>) -> Result<Self, WorldError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| WorldError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml_str(&text)
    }

    /// Parses and validates a world from TOML text (format in the module docs).
    pub fn from_toml_str(text: &str) -> Result<Self, WorldError> {
        let file: WorldFile = toml::from_str(text).map_err(|e| WorldError::Parse(e.to_string()))?;
        file.into_world()
    }

    /// The paper's doorway world, `sim/worlds/doorway.toml`, compiled in.
    pub fn doorway() -> Self {
        // The file is part of this crate and a unit test loads it, so a failure here is a
        // build defect, not an input error.
        #[allow(clippy::expect_used)]
        Self::from_toml_str(DOORWAY_TOML).expect("sim/worlds/doorway.toml is valid")
    }

    /// A world of [`SHIPPED_WORLDS`] by name.
    pub fn shipped(name: &str) -> Option<Self> {
        let (_, text) = SHIPPED_WORLDS.iter().find(|(n, _)| *n == name)?;
        // The files are part of this crate and a unit test loads each, so a failure here is
        // a build defect, not an input error.
        #[allow(clippy::expect_used)]
        Some(Self::from_toml_str(text).expect("a shipped world is valid"))
    }

    /// A named pose.
    pub fn pose(&self, name: &str) -> Option<Pose2> {
        self.poses.get(name).copied()
    }

    /// A named region.
    pub fn region(&self, name: &str) -> Option<&Region> {
        self.regions.get(name)
    }

    /// A named path.
    pub fn path(&self, name: &str) -> Option<&Path> {
        self.paths.get(name)
    }

    /// Clearance of the filled polygon `poly`: distance to the nearest wall, 0 if it
    /// touches or contains one.
    pub fn polygon_clearance(&self, poly: &ConvexPolygon) -> Clearance {
        let at = poly
            .vertices()
            .first()
            .copied()
            .unwrap_or_else(Point2::origin);
        self.polygon_clearance_nearer(poly, Clearance::none(at))
    }

    /// `nearest.nearer(self.polygon_clearance(poly))`, without looking at the walls that
    /// cannot be nearer than `nearest` (the same result, ties kept by `nearest`).
    pub fn polygon_clearance_nearer(&self, poly: &ConvexPolygon, nearest: Clearance) -> Clearance {
        let mut nearest = nearest;
        let bounds = poly.bounds();
        for (i, w) in self.walls.iter().enumerate() {
            if cannot_be_nearer(bounds.distance_squared(&w.segment.bounds()), 0.0, &nearest) {
                continue;
            }
            let c = poly.closest_to_segment(&w.segment);
            nearest = nearest.nearer(Clearance {
                distance_m: c.distance_m,
                wall: Some(i),
                robot_point: c.on_first,
                wall_point: c.on_second,
            });
        }
        nearest
    }

    /// Clearance of the robot's chassis (`footprint` at `pose`).
    pub fn footprint_clearance(&self, footprint: &Footprint, pose: &Pose2) -> Clearance {
        self.polygon_clearance(&ConvexPolygon::footprint_at(footprint, pose))
    }

    /// True when the chassis at `pose` touches or overlaps a wall.
    pub fn footprint_collides(&self, footprint: &Footprint, pose: &Pose2) -> bool {
        self.footprint_clearance(footprint, pose).is_collision()
    }

    /// Clearance of a world point.
    pub fn point_clearance(&self, p: Point2<f64>) -> Clearance {
        self.circle_clearance(p, 0.0)
    }

    /// Clearance of a disc in the world: distance from its centre to the nearest wall minus
    /// its radius, floored at 0.
    pub fn circle_clearance(&self, center: Point2<f64>, radius_m: f64) -> Clearance {
        self.circle_clearance_nearer(center, radius_m, Clearance::none(center))
    }

    /// `nearest.nearer(self.circle_clearance(center, radius_m))`, without looking at the
    /// walls that cannot be nearer than `nearest` (the same result, ties kept by `nearest`).
    fn circle_clearance_nearer(
        &self,
        center: Point2<f64>,
        radius_m: f64,
        nearest: Clearance,
    ) -> Clearance {
        let mut nearest = nearest;
        let at = Bounds::point(center);
        for (i, w) in self.walls.iter().enumerate() {
            if cannot_be_nearer(at.distance_squared(&w.segment.bounds()), radius_m, &nearest) {
                continue;
            }
            let on_wall = w.segment.closest_point(center);
            let d = (on_wall - center).norm();
            let toward = if d > 0.0 {
                center + (on_wall - center) * (radius_m.min(d) / d)
            } else {
                center
            };
            nearest = nearest.nearer(Clearance {
                distance_m: (d - radius_m).max(0.0),
                wall: Some(i),
                robot_point: toward,
                wall_point: on_wall,
            });
        }
        nearest
    }

    /// The free width across a line through `p` at right angles to `heading_rad`: from the
    /// nearest wall on its left to the nearest on its right, each looked for up to
    /// [`FREE_WIDTH_REACH_M`] away (infinite when either side is open that far).
    pub fn free_width_m(&self, p: Point2<f64>, heading_rad: f64) -> f64 {
        let normal = Vector2::new(-heading_rad.sin(), heading_rad.cos());
        let side = |sign: f64| {
            let ray = Segment::new(p, p + normal * (sign * FREE_WIDTH_REACH_M));
            self.walls
                .iter()
                .filter_map(|w| ray.intersection(&w.segment))
                .map(|hit| (hit - p).norm())
                .fold(f64::INFINITY, f64::min)
        };
        side(1.0) + side(-1.0)
    }

    /// Smallest clearance of discs attached to the robot at `pose` (grippers, wheels'
    /// contact points). Infinite (no wall) when `circles` is empty.
    pub fn body_circles_clearance(&self, pose: &Pose2, circles: &[BodyCircle]) -> Clearance {
        self.body_circles_clearance_nearer(pose, circles, Clearance::none(pose.position()))
    }

    /// `nearest.nearer(self.body_circles_clearance(pose, circles))`, each disc looking only
    /// at the walls that could be nearer than the nearest found so far (the same result: the
    /// first disc and wall, in order, at the smallest distance; ties kept by `nearest`).
    pub fn body_circles_clearance_nearer(
        &self,
        pose: &Pose2,
        circles: &[BodyCircle],
        nearest: Clearance,
    ) -> Clearance {
        circles.iter().fold(nearest, |nearest, c| {
            let center = pose.world_from_body(Point2::new(c.x_m, c.y_m));
            self.circle_clearance_nearer(center, c.radius_m, nearest)
        })
    }

    /// Smallest clearance of the whole robot: the chassis and the attached discs.
    pub fn robot_clearance(
        &self,
        footprint: &Footprint,
        pose: &Pose2,
        extras: &[BodyCircle],
    ) -> Clearance {
        self.body_circles_clearance_nearer(pose, extras, self.footprint_clearance(footprint, pose))
    }
}

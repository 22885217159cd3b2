//! Exact 2D primitives: poses, segments, convex polygons, and the distances between them.

use nalgebra::{Point2, Vector2};
use serde::{Deserialize, Serialize};

use handguide_protocol::robot::Footprint;

/// Planar poses are the control core's: one type for the sim, the nodes and odometry.
pub use handguide_control::steering::Pose2;

/// A line segment from `a` to `b` (a wall, a polygon edge).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// One end.
    pub a: Point2<f64>,
    /// The other end.
    pub b: Point2<f64>,
}

/// The distance between two sets and a pair of points that realises it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Closest {
    /// Distance, 0 when the sets touch or overlap.
    pub distance_m: f64,
    /// The point on the first set.
    pub on_first: Point2<f64>,
    /// The point on the second set.
    pub on_second: Point2<f64>,
}

impl Closest {
    fn between(on_first: Point2<f64>, on_second: Point2<f64>) -> Self {
        Closest {
            distance_m: (on_second - on_first).norm(),
            on_first,
            on_second,
        }
    }

    fn touching(at: Point2<f64>) -> Self {
        Closest {
            distance_m: 0.0,
            on_first: at,
            on_second: at,
        }
    }

    fn nearer(self, other: Closest) -> Closest {
        if other.distance_m < self.distance_m {
            other
        } else {
            self
        }
    }
}

fn cross(u: Vector2<f64>, v: Vector2<f64>) -> f64 {
    u.x * v.y - u.y * v.x
}

/// Sign of the turn `a → b → c`: > 0 counter-clockwise, < 0 clockwise, 0 collinear.
fn orient(a: Point2<f64>, b: Point2<f64>, c: Point2<f64>) -> f64 {
    cross(b - a, c - a)
}

/// An axis-aligned box around a set: the broad phase of the clearance queries. The distance
/// between two sets is never less than the distance between their boxes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Bounds {
    min: Point2<f64>,
    max: Point2<f64>,
}

impl Bounds {
    fn around(points: impl IntoIterator<Item = Point2<f64>>) -> Self {
        points.into_iter().fold(
            Bounds {
                min: Point2::new(f64::INFINITY, f64::INFINITY),
                max: Point2::new(f64::NEG_INFINITY, f64::NEG_INFINITY),
            },
            |b, p| Bounds {
                min: Point2::new(b.min.x.min(p.x), b.min.y.min(p.y)),
                max: Point2::new(b.max.x.max(p.x), b.max.y.max(p.y)),
            },
        )
    }

    /// The box of a single point.
    pub(super) fn point(p: Point2<f64>) -> Self {
        Bounds { min: p, max: p }
    }

    /// Squared distance between the two boxes (0 when they overlap).
    pub(super) fn distance_squared(&self, other: &Bounds) -> f64 {
        let dx = (other.min.x - self.max.x)
            .max(self.min.x - other.max.x)
            .max(0.0);
        let dy = (other.min.y - self.max.y)
            .max(self.min.y - other.max.y)
            .max(0.0);
        dx * dx + dy * dy
    }
}

impl Segment {
    /// The segment from `a` to `b`.
    pub const fn new(a: Point2<f64>, b: Point2<f64>) -> Self {
        Segment { a, b }
    }

    /// Its length.
    pub fn length_m(&self) -> f64 {
        (self.b - self.a).norm()
    }

    /// Its axis-aligned box.
    pub(super) fn bounds(&self) -> Bounds {
        Bounds::around([self.a, self.b])
    }

    /// The point at parameter `t` in `[0, 1]` from `a` to `b`.
    pub fn at(&self, t: f64) -> Point2<f64> {
        self.a + (self.b - self.a) * t
    }

    /// The point of the segment nearest to `p`.
    pub fn closest_point(&self, p: Point2<f64>) -> Point2<f64> {
        let d = self.b - self.a;
        let len2 = d.norm_squared();
        if len2 == 0.0 {
            return self.a;
        }
        let t = ((p - self.a).dot(&d) / len2).clamp(0.0, 1.0);
        self.at(t)
    }

    /// Distance from `p` to the segment.
    pub fn distance_to_point(&self, p: Point2<f64>) -> f64 {
        (p - self.closest_point(p)).norm()
    }

    /// True when `p`, known to be collinear with the segment, lies within its bounding box.
    fn spans(&self, p: Point2<f64>) -> bool {
        p.x >= self.a.x.min(self.b.x)
            && p.x <= self.a.x.max(self.b.x)
            && p.y >= self.a.y.min(self.b.y)
            && p.y <= self.a.y.max(self.b.y)
    }

    /// A common point of the two segments (touching counts), if any.
    pub fn intersection(&self, other: &Segment) -> Option<Point2<f64>> {
        let (p, q) = (self, other);
        let d1 = orient(q.a, q.b, p.a);
        let d2 = orient(q.a, q.b, p.b);
        let d3 = orient(p.a, p.b, q.a);
        let d4 = orient(p.a, p.b, q.b);
        if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0))
            && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0))
        {
            // Proper crossing: solve p.a + t (p.b - p.a) on the line of q.
            let t = d1 / (d1 - d2);
            return Some(p.at(t));
        }
        // Touching or collinear overlap: some endpoint lies on the other segment.
        [(d1, q, p.a), (d2, q, p.b), (d3, p, q.a), (d4, p, q.b)]
            .into_iter()
            .find(|(d, seg, pt)| *d == 0.0 && seg.spans(*pt))
            .map(|(_, _, pt)| pt)
    }

    /// Exact distance between two segments and the closest pair (first point on `self`).
    /// Crossing or touching segments are at distance 0; otherwise in the plane the minimum
    /// is reached at an endpoint of one of them.
    pub fn closest_to_segment(&self, other: &Segment) -> Closest {
        if let Some(p) = self.intersection(other) {
            return Closest::touching(p);
        }
        let from_self = |p: Point2<f64>| Closest::between(p, other.closest_point(p));
        let from_other = |q: Point2<f64>| Closest::between(self.closest_point(q), q);
        from_self(self.a)
            .nearer(from_self(self.b))
            .nearer(from_other(other.a))
            .nearer(from_other(other.b))
    }

    /// Distance between two segments.
    pub fn distance_to_segment(&self, other: &Segment) -> f64 {
        self.closest_to_segment(other).distance_m
    }
}

/// A convex polygon, vertices counter-clockwise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConvexPolygon {
    vertices: Vec<Point2<f64>>,
}

impl ConvexPolygon {
    /// The polygon with these vertices, which must be convex and counter-clockwise (not
    /// checked; the constructors in this module guarantee it).
    pub fn from_ccw_vertices(vertices: Vec<Point2<f64>>) -> Self {
        ConvexPolygon { vertices }
    }

    /// The robot's chassis outline at `pose`: the footprint rectangle (body frame) moved into
    /// the world.
    pub fn footprint_at(footprint: &Footprint, pose: &Pose2) -> Self {
        let body = [
            (footprint.x_min_m, footprint.y_min_m),
            (footprint.x_max_m, footprint.y_min_m),
            (footprint.x_max_m, footprint.y_max_m),
            (footprint.x_min_m, footprint.y_max_m),
        ];
        ConvexPolygon::from_ccw_vertices(
            body.iter()
                .map(|&(x, y)| pose.world_from_body(Point2::new(x, y)))
                .collect(),
        )
    }

    /// An oriented rectangle: centre, full size along its own axes, rotation.
    pub fn rectangle(center: Point2<f64>, size: [f64; 2], yaw_rad: f64) -> Self {
        let (hx, hy) = (size[0] / 2.0, size[1] / 2.0);
        Self::footprint_at(
            &Footprint {
                x_min_m: -hx,
                x_max_m: hx,
                y_min_m: -hy,
                y_max_m: hy,
            },
            &Pose2::new(center.x, center.y, yaw_rad),
        )
    }

    /// The vertices, counter-clockwise.
    pub fn vertices(&self) -> &[Point2<f64>] {
        &self.vertices
    }

    /// Its axis-aligned box.
    pub(super) fn bounds(&self) -> Bounds {
        Bounds::around(self.vertices.iter().copied())
    }

    /// The edges, each from a vertex to the next.
    pub fn edges(&self) -> impl Iterator<Item = Segment> + '_ {
        let n = self.vertices.len();
        (0..n).map(move |i| Segment::new(self.vertices[i], self.vertices[(i + 1) % n]))
    }

    /// True when `p` is inside or on the boundary.
    pub fn contains(&self, p: Point2<f64>) -> bool {
        self.edges().all(|e| orient(e.a, e.b, p) >= 0.0)
    }

    /// Exact distance from the filled polygon to a segment (0 when the segment crosses the
    /// boundary or lies inside), with the closest pair (first point on the polygon).
    pub fn closest_to_segment(&self, seg: &Segment) -> Closest {
        if self.contains(seg.a) {
            return Closest::touching(seg.a);
        }
        let far = Closest {
            distance_m: f64::INFINITY,
            on_first: seg.a,
            on_second: seg.a,
        };
        self.edges()
            .map(|e| e.closest_to_segment(seg))
            .fold(far, Closest::nearer)
    }

    /// Exact distance from the filled polygon to a point (0 inside), with the closest pair
    /// (first point on the polygon).
    pub fn closest_to_point(&self, p: Point2<f64>) -> Closest {
        self.closest_to_segment(&Segment::new(p, p))
    }
}

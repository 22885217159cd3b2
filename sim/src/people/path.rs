//! A polyline parametrised by arc length, with local projection (paths may fold back on
//! themselves, like the doorway's in-and-out path).

use nalgebra::{Point2, Vector2};

use super::{PeopleError, invalid};

/// A path to follow: a polyline with its cumulative arc length.
#[derive(Debug, Clone, PartialEq)]
pub struct PathTrack {
    points: Vec<Point2<f64>>,
    /// `cum[i]` is the arc length at `points[i]`.
    cum: Vec<f64>,
}

impl PathTrack {
    /// A path through `points`. Repeated consecutive points are dropped; at least two
    /// distinct, finite points are required.
    pub fn new(points: Vec<Point2<f64>>) -> Result<Self, PeopleError> {
        let mut kept: Vec<Point2<f64>> = Vec::with_capacity(points.len());
        for (i, p) in points.iter().enumerate() {
            if !(p.x.is_finite() && p.y.is_finite()) {
                return Err(invalid(
                    format!("path[{i}]"),
                    format!("must be finite, is {p:?}"),
                ));
            }
            if kept.last().is_none_or(|q| (p - q).norm() > 1e-9) {
                kept.push(*p);
            }
        }
        if kept.len() < 2 {
            return Err(invalid("path", "must have at least two distinct waypoints"));
        }
        let mut cum = Vec::with_capacity(kept.len());
        let mut s = 0.0;
        cum.push(0.0);
        for w in kept.windows(2) {
            s += (w[1] - w[0]).norm();
            cum.push(s);
        }
        Ok(PathTrack { points: kept, cum })
    }

    /// Total arc length.
    pub fn length_m(&self) -> f64 {
        self.cum.last().copied().unwrap_or(0.0)
    }

    /// The last waypoint.
    pub fn end(&self) -> Point2<f64> {
        self.points[self.points.len() - 1]
    }

    /// Index of the segment containing arc length `s` (clamped to the path).
    fn segment_at(&self, s: f64) -> usize {
        let n = self.points.len() - 1;
        // First cumulative length strictly above s, minus one.
        let i = self.cum.partition_point(|&c| c <= s);
        i.saturating_sub(1).min(n - 1)
    }

    /// Index of the segment containing arc length `s`, for per-segment properties.
    pub fn segment_index(&self, s: f64) -> usize {
        self.segment_at(s)
    }

    /// Number of segments.
    pub fn segment_count(&self) -> usize {
        self.points.len() - 1
    }

    /// The point at arc length `s` (clamped to the path).
    pub fn point_at(&self, s: f64) -> Point2<f64> {
        let s = s.clamp(0.0, self.length_m());
        let i = self.segment_at(s);
        let (a, b) = (self.points[i], self.points[i + 1]);
        let len = self.cum[i + 1] - self.cum[i];
        a + (b - a) * ((s - self.cum[i]) / len)
    }

    /// Unit direction of the segment containing `s`.
    pub fn tangent_at(&self, s: f64) -> Vector2<f64> {
        let i = self.segment_at(s.clamp(0.0, self.length_m()));
        (self.points[i + 1] - self.points[i]).normalize()
    }

    /// Heading of the chord from `s − half` to `s + half` (clamped to the path): a direction
    /// that turns smoothly through the corners.
    pub fn chord_heading(&self, s: f64, half_m: f64) -> f64 {
        let a = self.point_at(s - half_m);
        let b = self.point_at(s + half_m);
        let d = b - a;
        if d.norm() < 1e-9 {
            let t = self.tangent_at(s);
            t.y.atan2(t.x)
        } else {
            d.y.atan2(d.x)
        }
    }

    /// The arc length in `[lo, hi]` of the path point nearest `p`, and its distance.
    pub fn project_within(&self, p: Point2<f64>, lo: f64, hi: f64) -> (f64, f64) {
        let lo = lo.clamp(0.0, self.length_m());
        let hi = hi.clamp(lo, self.length_m());
        let mut best = (lo, (self.point_at(lo) - p).norm());
        for i in self.segment_at(lo)..=self.segment_at(hi) {
            let (s0, s1) = (self.cum[i].max(lo), self.cum[i + 1].min(hi));
            if s1 < s0 {
                continue;
            }
            let a = self.point_at(s0);
            let b = self.point_at(s1);
            let ab = b - a;
            let len2 = ab.norm_squared();
            let u = if len2 > 0.0 {
                ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let q = a + ab * u;
            let d = (q - p).norm();
            if d < best.1 {
                best = (s0 + (s1 - s0) * u, d);
            }
        }
        best
    }
}

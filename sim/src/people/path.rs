//! A polyline parametrised by arc length, with local projection (paths may fold back on
//! themselves, like the doorway's in-and-out path).

use nalgebra::{Point2, Vector2};

use super::{PeopleError, invalid};

/// Where a path doubles back: it turns by more than a given angle within a given length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hairpin {
    /// The middle of the turn: the middle of the window centres that turn the most.
    pub apex_m: f64,
    /// Where the path goes on after it (half a window past the apex), m.
    pub exit_m: f64,
    /// How far the path turns over the window, counter-clockwise positive, rad.
    pub turn_rad: f64,
}

/// Half-length of the chords whose headings a hairpin's turn is measured between.
const HAIRPIN_CHORD_HALF_M: f64 = 0.1;
/// Windows turning within this of a hairpin's largest turn count as its plateau.
const HAIRPIN_PLATEAU_RAD: f64 = 0.02;
/// Arc-length step of the hairpin search.
const HAIRPIN_STEP_M: f64 = 0.02;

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

    /// The places where the path turns by more than `above_rad` within `window_m` of arc
    /// length (measured between the headings of short chords at the window's ends, wholly
    /// inside the path), in order: one per run of windows above the angle, at the middle
    /// of the windows that turn the most. None for a non-positive or non-finite angle or window.
    pub fn hairpins(&self, window_m: f64, above_rad: f64) -> Vec<Hairpin> {
        let mut out = Vec::new();
        let half = window_m / 2.0;
        if !(window_m.is_finite() && above_rad.is_finite() && window_m > 0.0 && above_rad > 0.0) {
            return out;
        }
        let turn_at = |s: f64| {
            let a = self.chord_heading(s - half, HAIRPIN_CHORD_HALF_M);
            let b = self.chord_heading(s + half, HAIRPIN_CHORD_HALF_M);
            super::wrap_angle(b - a)
        };
        let (lo, hi) = (
            half + HAIRPIN_CHORD_HALF_M,
            self.length_m() - half - HAIRPIN_CHORD_HALF_M,
        );
        // A run of windows above the angle: the largest turn, and the first and last window
        // within `HAIRPIN_PLATEAU_RAD` of it (a turn between two straights is the largest over
        // a range of window centres: its apex is their middle).
        let mut run: Option<(f64, f64, f64)> = None;
        let mut k = 0u32;
        loop {
            let s = lo + f64::from(k) * HAIRPIN_STEP_M;
            k += 1;
            let turn = if s <= hi { turn_at(s) } else { 0.0 };
            if turn.abs() > above_rad {
                run = Some(match run {
                    None => (turn, s, s),
                    Some((best, _, _)) if turn.abs() > best.abs() + HAIRPIN_PLATEAU_RAD => {
                        (turn, s, s)
                    }
                    Some((best, first, _)) if turn.abs() >= best.abs() - HAIRPIN_PLATEAU_RAD => {
                        let best = if turn.abs() > best.abs() { turn } else { best };
                        (best, first, s)
                    }
                    Some(r) => r,
                });
            } else if let Some((turn_rad, first, last)) = run.take() {
                let apex_m = 0.5 * (first + last);
                out.push(Hairpin {
                    apex_m,
                    exit_m: apex_m + half,
                    turn_rad,
                });
            }
            if s > hi {
                return out;
            }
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

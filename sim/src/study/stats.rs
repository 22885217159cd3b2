//! Summary statistics of a study's cells.

use serde::Serialize;

use crate::summary::RunSummary;

/// A sample's distribution: count, mean, standard deviation (n − 1), and the five numbers of
/// a box plot (quartiles by linear interpolation between order statistics, as numpy's
/// default).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Distribution {
    /// Sample size.
    pub n: usize,
    /// Mean (NaN when empty).
    pub mean: f64,
    /// Sample standard deviation (0 for one value, NaN when empty).
    pub sd: f64,
    /// Smallest.
    pub min: f64,
    /// First quartile.
    pub q1: f64,
    /// Median.
    pub median: f64,
    /// Third quartile.
    pub q3: f64,
    /// Largest.
    pub max: f64,
}

impl Distribution {
    /// Of the finite values of `values` (non-finite ones are left out).
    pub fn of(values: impl IntoIterator<Item = f64>) -> Distribution {
        let mut v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
        v.sort_by(f64::total_cmp);
        let n = v.len();
        if n == 0 {
            return Distribution {
                n,
                mean: f64::NAN,
                sd: f64::NAN,
                min: f64::NAN,
                q1: f64::NAN,
                median: f64::NAN,
                q3: f64::NAN,
                max: f64::NAN,
            };
        }
        let mean = v.iter().sum::<f64>() / n as f64;
        let sd = if n > 1 {
            (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        } else {
            0.0
        };
        let q = |p: f64| {
            let at = p * (n - 1) as f64;
            let lo = at.floor() as usize;
            let hi = at.ceil() as usize;
            v[lo] + (v[hi] - v[lo]) * (at - lo as f64)
        };
        Distribution {
            n,
            mean,
            sd,
            min: v[0],
            q1: q(0.25),
            median: q(0.5),
            q3: q(0.75),
            max: v[n - 1],
        }
    }
}

/// What a cell (one world, one condition) of a study measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Aggregate {
    /// Trials run.
    pub trials: usize,
    /// Trials completed within the time limit.
    pub completed: usize,
    /// Completion time of the completed trials, s.
    pub time_s: Distribution,
    /// Reorientation stops per trial (all trials).
    pub stops: Distribution,
    /// Time spent reorienting per trial, s.
    pub stop_time_s: Distribution,
    /// Collisions (onsets of contact) summed over the trials.
    pub collisions: u64,
    /// Trials with at least one collision.
    pub trials_with_collision: usize,
    /// Time in contact summed over the trials, s.
    pub contact_time_s: f64,
    /// Smallest clearance with the arms over every trial, m.
    pub min_clearance_m: f64,
    /// Mean pull per trial (the larger gripper's force, averaged over the run), N.
    pub mean_pull_n: Distribution,
    /// Peak pull per trial, N.
    pub peak_pull_n: Distribution,
    /// Path length per trial, m.
    pub path_length_m: Distribution,
    /// Yaw turned on the spot per trial, rad.
    pub on_spot_turn_rad: Distribution,
    /// Planar RMS jerk per trial, m/s³.
    pub jerk_rms_mps3: Distribution,
    /// Yaw RMS jerk per trial, rad/s³.
    pub yaw_jerk_rms_radps3: Distribution,
}

impl Aggregate {
    /// Of these runs.
    pub fn of<'a>(runs: impl IntoIterator<Item = &'a RunSummary>) -> Aggregate {
        let runs: Vec<&RunSummary> = runs.into_iter().collect();
        let d = |f: fn(&RunSummary) -> f64| Distribution::of(runs.iter().map(|r| f(r)));
        Aggregate {
            trials: runs.len(),
            completed: runs.iter().filter(|r| r.completed).count(),
            time_s: Distribution::of(runs.iter().filter(|r| r.completed).map(|r| r.duration_s)),
            stops: d(|r| r.reorientation_stops as f64),
            stop_time_s: d(|r| r.reorientation_time_s),
            collisions: runs.iter().map(|r| r.collisions).sum(),
            trials_with_collision: runs.iter().filter(|r| r.collisions > 0).count(),
            contact_time_s: runs.iter().map(|r| r.time_in_collision_s).sum(),
            min_clearance_m: runs
                .iter()
                .map(|r| r.min_clearance_with_arms_m)
                .fold(f64::INFINITY, f64::min),
            mean_pull_n: d(|r| r.mean_force_n),
            peak_pull_n: d(|r| r.peak_force_n),
            path_length_m: d(|r| r.path_length_m),
            on_spot_turn_rad: d(|r| r.on_spot_turn_rad),
            jerk_rms_mps3: d(|r| r.jerk_rms_mps3),
            yaw_jerk_rms_radps3: d(|r| r.yaw_jerk_rms_radps3),
        }
    }
}

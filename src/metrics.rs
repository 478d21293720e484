//! Tracking metrics, in one place for the simulator, the environments, the batch engine and
//! the tuner.
//!
//! Per tick `k` (time `t_k = k dt`), with `p_k` the true pose after the robot's step, that is
//! at time `t_{k+1}`, and `r_j` the reference sample of row `j`:
//!
//! - **aligned** (the default everywhere): `c_k = |p_k - r_{k+1}|^2 + wrap(theta_k -
//!   theta_{r,k+1})^2`, with the row `min(k+1, last)`: the pose is compared with the reference
//!   of its own time;
//! - **legacy** (`tracking_cost_legacy`): the same against `r_k`, the reference the controller
//!   used at tick `k`. This is the pairing of the established implementation and of figures
//!   published with it; it compares the pose with the reference one tick older, so it pays a
//!   controller for lagging behind the reference.
//!
//! Per episode of `N` ticks: `tracking_cost = mean c_k`, `rms_pos = sqrt(mean |p_k - r_{k+1}|^2)`,
//! `rms_heading = sqrt(mean wrap(...)^2)` (both aligned), `tracking_cost_legacy` the mean of the
//! legacy `c_k`, `final_error = |p_N - goal|`, and `collided` when any tick collided.

use serde::{Deserialize, Serialize};

use crate::math::Pose;
use crate::model::planner::{RefSample, Reference};
use crate::real::Real;

/// The error terms of one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TickError<T = f64> {
    /// `|p - p_ref|^2`.
    pub pos2: T,
    /// `wrap(theta - theta_ref)^2`.
    pub heading2: T,
}

impl<T: Real> TickError<T> {
    #[inline]
    pub fn new(pose: &Pose<T>, reference: &RefSample) -> Self {
        let dx = pose.x - reference.x;
        let dy = pose.y - reference.y;
        let dth = (pose.theta - reference.theta).wrap_angle();
        Self {
            pos2: dx * dx + dy * dy,
            heading2: dth * dth,
        }
    }

    /// The tracking error of tick `k`: `pose`, the pose after the tick (time `(k+1) dt`),
    /// against the reference of the same time, row `min(k+1, last)`. The one place the
    /// aligned pairing is written (the plain and the dual-number simulations both use it).
    #[inline]
    pub fn after_tick(pose: &Pose<T>, reference: &Reference, k: usize) -> Self {
        Self::new(pose, reference.at_tick(k + 1))
    }

    /// The per-tick cost `c_k`.
    #[inline]
    pub fn cost(&self) -> T {
        self.pos2 + self.heading2
    }
}

/// Metrics of a whole episode.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct EpisodeMetrics<T = f64> {
    /// Mean aligned cost.
    pub tracking_cost: T,
    pub rms_pos: T,
    pub rms_heading: T,
    pub final_error: T,
    pub collided: bool,
    /// Mean legacy cost (the reference one tick older).
    pub tracking_cost_legacy: T,
    /// Ticks the metrics cover.
    pub ticks: usize,
    /// Ticks on which the law's own command failed and its fallback was used (MPC: a solve
    /// that did not converge, replaced by the geometric law's command; 0 for the geometric
    /// law). Reported as `mpc_fallbacks` (the name results have always had).
    #[serde(rename = "mpc_fallbacks")]
    pub fallbacks: usize,
}

/// Names of the episode metrics, in the order of [`EpisodeMetrics::values`].
pub const METRIC_NAMES: [&str; 6] = [
    "tracking_cost",
    "rms_pos",
    "rms_heading",
    "final_error",
    "collided",
    "tracking_cost_legacy",
];

impl<T: Real> EpisodeMetrics<T> {
    /// The metrics as numbers (collided as 0 or 1), in the order of [`METRIC_NAMES`].
    pub fn values(&self) -> [T; 6] {
        [
            self.tracking_cost,
            self.rms_pos,
            self.rms_heading,
            self.final_error,
            T::cst(f64::from(u8::from(self.collided))),
            self.tracking_cost_legacy,
        ]
    }
}

/// Running sums over the ticks of an episode.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MetricsAccumulator<T = f64> {
    pub ticks: usize,
    pub sum_pos2: T,
    pub sum_heading2: T,
    /// Sum of the legacy costs.
    pub sum_legacy: T,
    pub collided: bool,
    pub fallbacks: usize,
}

impl<T: Real> MetricsAccumulator<T> {
    /// Add a tick: its aligned and its legacy error.
    #[inline]
    pub fn add(&mut self, err: &TickError<T>, legacy: &TickError<T>, collided: bool) {
        self.ticks += 1;
        self.sum_pos2 += err.pos2;
        self.sum_heading2 += err.heading2;
        self.sum_legacy += legacy.cost();
        self.collided |= collided;
    }

    /// The episode's metrics, with the final pose and the goal position.
    pub fn finish(&self, final_pose: &Pose<T>, goal: (f64, f64)) -> EpisodeMetrics<T> {
        let n = self.ticks.max(1) as f64;
        EpisodeMetrics {
            tracking_cost: (self.sum_pos2 + self.sum_heading2) / n,
            rms_pos: (self.sum_pos2 / n).sqrt(),
            rms_heading: (self.sum_heading2 / n).sqrt(),
            final_error: (final_pose.x - goal.0).hypot(final_pose.y - goal.1),
            collided: self.collided,
            tracking_cost_legacy: self.sum_legacy / n,
            ticks: self.ticks,
            fallbacks: self.fallbacks,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn costs_and_episode_metrics() {
        let r = RefSample {
            x: 1.0,
            y: 1.0,
            theta: 3.1,
            ..Default::default()
        };
        let e = TickError::new(&Pose::new(1.3, 0.6, -3.1), &r);
        assert!((e.pos2 - 0.25).abs() < 1e-12);
        // -3.1 - 3.1 wraps to 2 pi - 6.2 = 0.0832
        let w = std::f64::consts::TAU - 6.2;
        assert!((e.heading2 - w * w).abs() < 1e-12);
        assert!((e.cost() - 0.25 - w * w).abs() < 1e-12);

        let mut acc = MetricsAccumulator::default();
        let e = |pos2, heading2| TickError { pos2, heading2 };
        acc.add(&e(1.0, 4.0), &e(0.5, 0.5), false);
        acc.add(&e(3.0, 0.0), &e(2.0, 1.0), true);
        let m = acc.finish(&Pose::new(3.0, 4.0, 0.0), (0.0, 0.0));
        assert_eq!(m.tracking_cost, 4.0);
        assert_eq!(m.tracking_cost_legacy, 2.0);
        assert_eq!(m.rms_pos, 2f64.sqrt());
        assert_eq!(m.rms_heading, 2f64.sqrt());
        assert_eq!(m.final_error, 5.0);
        assert!(m.collided);
        assert_eq!(m.ticks, 2);
        assert_eq!(m.values()[4], 1.0);
        assert_eq!(m.values()[5], 2.0);
    }
}

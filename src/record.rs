//! The records of a run, as its log keeps them: the simulator's tick ([`TickRecord`], the
//! columns of [`SIGNALS`]) and a robot's onboard step ([`OnboardRecord`], the columns of
//! [`onboard_signals`], each the simulator's column of the same name where both have it).
//! One definition of every column's name and order.

use nalgebra::Matrix3;

use crate::control::geometric::PiState;
use crate::math::{Pose, Wheels};
use crate::metrics::TickError;
use crate::model::planner::RefSample;
use crate::model::robot::BodySpeed;
use crate::model::sensors::Readings;

/// Everything one tick produced: the signals of the golden logs, plus the cost and collision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickRecord {
    pub k: usize,
    pub t: f64,
    pub ref_idx: usize,
    /// True pose after the robot's step.
    pub pose: Pose,
    /// The pose the controller used.
    pub est: Pose,
    /// The estimator's internal estimate after this tick's update.
    pub hat_post: Pose,
    /// The estimator's internal estimate of the tick before.
    pub hat_plot: Pose,
    pub meas: Pose,
    /// Motor outputs given to the estimator (the previous tick's).
    pub u_in: Wheels,
    /// Encoder speeds used by the PI loops.
    pub u_hat: Wheels,
    pub reference: RefSample,
    /// Wheel command sent to the robot (clipped).
    pub cmd: Wheels,
    /// Motor output after the step, before slip.
    pub wheels: Wheels,
    pub body: BodySpeed,
    pub pi: PiState,
    pub det_s: f64,
    /// Covariance after the tick (NaN for dead reckoning).
    pub p: Matrix3<f64>,
    /// The pose against the reference of its own time, row `min(k+1, last)` (see
    /// [`crate::metrics`]).
    pub error: TickError,
    /// The pose against `reference`, the row of tick `k` (the legacy pairing).
    pub error_legacy: TickError,
    pub collided: bool,
    /// The errors of the tracking cost, signed: the distance (m) from the pose to the
    /// reference of its own time (row `min(k+1, last)`) and the heading error
    /// `wrap(theta - theta_ref)` (rad).
    pub err_pos: f64,
    pub err_heading: f64,
    /// The estimate minus the true pose it refers to (the pose before this tick's step), the
    /// heading wrapped.
    pub est_error: Pose,
}

/// Names of the logged signals, in the order of [`TickRecord::values`] (the golden columns,
/// then `cost`, `collided`, `cost_legacy`, the tracking errors and the estimation errors).
pub const SIGNALS: [&str; 56] = [
    "k",
    "t",
    "ref_idx",
    "x",
    "y",
    "theta",
    "est_x",
    "est_y",
    "est_theta",
    "hat_post_x",
    "hat_post_y",
    "hat_post_theta",
    "hat_plot_x",
    "hat_plot_y",
    "hat_plot_theta",
    "meas_x",
    "meas_y",
    "meas_theta",
    "ur_in",
    "ul_in",
    "ur_hat",
    "ul_hat",
    "ref_x",
    "ref_y",
    "ref_theta",
    "ref_vx",
    "ref_vy",
    "ref_omega",
    "ref_ax",
    "ref_ay",
    "ur_cmd",
    "ul_cmd",
    "ur",
    "ul",
    "v",
    "w",
    "ir",
    "il",
    "detS",
    "P00",
    "P01",
    "P02",
    "P10",
    "P11",
    "P12",
    "P20",
    "P21",
    "P22",
    "cost",
    "collided",
    "cost_legacy",
    "err_pos",
    "err_heading",
    "est_err_x",
    "est_err_y",
    "est_err_theta",
];

impl TickRecord {
    /// The signals as numbers, in the order of [`SIGNALS`].
    pub fn values(&self) -> [f64; 56] {
        let head = [self.k as f64, self.t, self.ref_idx as f64];
        let wheels_in = [self.u_in.r, self.u_in.l, self.u_hat.r, self.u_hat.l];
        let motion = [
            self.cmd.r,
            self.cmd.l,
            self.wheels.r,
            self.wheels.l,
            self.body.v,
            self.body.omega,
            self.pi.ir,
            self.pi.il,
            self.det_s,
        ];
        let tail = [
            self.error.cost(),
            f64::from(u8::from(self.collided)),
            self.error_legacy.cost(),
            self.err_pos,
            self.err_heading,
            self.est_error.x,
            self.est_error.y,
            self.est_error.theta,
        ];
        concat(&[
            &head,
            &pose_values(&self.pose),
            &pose_values(&self.est),
            &pose_values(&self.hat_post),
            &pose_values(&self.hat_plot),
            &pose_values(&self.meas),
            &wheels_in,
            &reference_values(&self.reference),
            &motion,
            &covariance_values(&self.p),
            &tail,
        ])
    }
}

/// The parts of a log row, one after the other (exactly `N` numbers).
pub(crate) fn concat<const N: usize>(parts: &[&[f64]]) -> [f64; N] {
    let mut out = [0.0; N];
    let mut i = 0;
    for part in parts {
        out[i..i + part.len()].copy_from_slice(part);
        i += part.len();
    }
    debug_assert_eq!(i, N);
    out
}

/// A pose's logged columns (`x, y, theta`).
pub(crate) fn pose_values(p: &Pose) -> [f64; 3] {
    [p.x, p.y, p.theta]
}

/// A reference sample's logged columns (`ref_x` .. `ref_ay`).
pub(crate) fn reference_values(r: &RefSample) -> [f64; 8] {
    [r.x, r.y, r.theta, r.vx, r.vy, r.omega, r.ax, r.ay]
}

/// A covariance's logged columns (`P00` .. `P22`, row by row).
pub(crate) fn covariance_values(p: &Matrix3<f64>) -> [f64; 9] {
    std::array::from_fn(|i| p[(i / 3, i % 3)])
}

/// One onboard step, as a robot's log records it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OnboardRecord {
    pub k: usize,
    pub t: f64,
    pub ref_idx: usize,
    pub readings: Readings,
    /// The pose the law used.
    pub est: Pose,
    /// The filter's internal estimate after the update.
    pub hat_post: Pose,
    pub reference: RefSample,
    /// The command (clipped).
    pub cmd: Wheels,
    /// Whether the command is a fallback of a law whose own solve failed.
    pub fallback: bool,
    pub integrators: (f64, f64),
    pub det_s: f64,
    pub p: Matrix3<f64>,
}

/// The simulator's columns ([`SIGNALS`]) an onboard log has too, as runs `(first, count)`:
/// tick and time, the encoders, the measurement, the estimates, the reference, the command,
/// the integrators, `det S` and the covariance.
const FROM_SIGNALS: [(&str, usize); 8] = [
    ("k", 3),
    ("ur_hat", 2),
    ("meas_x", 3),
    ("est_x", 6),
    ("ref_x", 8),
    ("ur_cmd", 2),
    ("ir", 2),
    ("detS", 10),
];

/// Names of an onboard log's columns, in the order of [`OnboardRecord::values`]: the
/// simulator's columns of the same names ([`SIGNALS`]), so that `diffsim identify` reads a
/// robot's log as it reads a simulated one, then `fallback` (1 where the law's own command
/// failed) and `has_meas` (0 on a tick without a pose measurement).
pub fn onboard_signals() -> Vec<&'static str> {
    let mut names: Vec<&'static str> = FROM_SIGNALS
        .iter()
        .flat_map(|&(first, n)| {
            let a = SIGNALS
                .iter()
                .position(|s| *s == first)
                .expect("a simulator column");
            SIGNALS[a..a + n].iter().copied()
        })
        .collect();
    names.extend(["fallback", "has_meas"]);
    names
}

/// The number of columns of an onboard log.
pub const ONBOARD_COLUMNS: usize = 38;

impl OnboardRecord {
    /// The columns, in the order of [`onboard_signals`] (a tick without a measurement has NaN
    /// in `meas_*` and 0 in `has_meas`).
    pub fn values(&self) -> [f64; ONBOARD_COLUMNS] {
        let m = self
            .readings
            .pose
            .unwrap_or(Pose::new(f64::NAN, f64::NAN, f64::NAN));
        let head = [
            self.k as f64,
            self.t,
            self.ref_idx as f64,
            self.readings.encoders.r,
            self.readings.encoders.l,
        ];
        let (ir, il) = self.integrators;
        concat(&[
            &head,
            &pose_values(&m),
            &pose_values(&self.est),
            &pose_values(&self.hat_post),
            &reference_values(&self.reference),
            &[self.cmd.r, self.cmd.l, ir, il, self.det_s],
            &covariance_values(&self.p),
            &[
                f64::from(u8::from(self.fallback)),
                f64::from(u8::from(self.readings.pose.is_some())),
            ],
        ])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::Command;
    use crate::onboard::Onboard;
    use crate::problem::Problem;
    use crate::sim::Sim;
    use std::sync::Arc;

    #[test]
    fn an_onboard_row_is_the_simulators_under_the_same_names() {
        let names = onboard_signals();
        assert_eq!(names.len(), ONBOARD_COLUMNS);
        assert_eq!(
            &names[3..8],
            &["ur_hat", "ul_hat", "meas_x", "meas_y", "meas_theta"]
        );
        assert_eq!(&names[ONBOARD_COLUMNS - 2..], &["fallback", "has_meas"]);
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/diffsim_env/problems/feasible.yaml"
        );
        let p = Arc::new(Problem::from_path(path).unwrap());
        let mut sim = Sim::new(p.clone(), 3);
        let mut board = Onboard::new(p).unwrap();
        for _ in 0..20 {
            let rec = *sim.tick(Command::Controller).unwrap();
            let readings = Readings {
                encoders: rec.u_hat,
                pose: Some(rec.meas),
            };
            let c = board.step(&readings, Command::Controller).unwrap();
            let (sim_row, row) = (rec.values(), board.record(&readings, c).values());
            for (j, name) in names.iter().enumerate() {
                match SIGNALS.iter().position(|s| s == name) {
                    Some(i) => assert_eq!(row[j].to_bits(), sim_row[i].to_bits(), "{name}"),
                    None => assert!(matches!(*name, "fallback" | "has_meas")),
                }
            }
        }
    }
}

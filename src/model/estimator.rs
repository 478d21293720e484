//! Pose estimation from the wheel encoders: dead reckoning or an extended Kalman filter. This
//! is the filter a robot runs on board; it takes a tick's sensor readings
//! ([`Readings`]: encoder speeds and a pose measurement or none), which the simulated plant
//! draws from the truth ([`crate::model::sensors`]) and a real robot reads from its hardware.
//!
//! **Prediction** (both kinds) from the encoder speeds `u_hat` with the estimator's own `r`,
//! `L` and the heading before the update: `v = r (u_hat,r + u_hat,l)/2`,
//! `omega = r (u_hat,r - u_hat,l)/L`, `x += v cos th dt`, `y += v sin th dt`, `th += omega dt`.
//!
//! **EKF.** `F = [[1, 0, -v sin th dt], [0, 1, v cos th dt], [0, 0, 1]]`,
//! `P <- F P F^T + Q`, `Q = diag(proc_pos_std^2, proc_pos_std^2, proc_theta_std^2)`.
//! With a pose measurement `z` and `R = diag(noise_pos^2, noise_pos^2, noise_angle^2)` (the
//! estimator's own figures, whatever the sensors' true noise), `H = I`: residual `y = z - x`
//! (angle wrapped), `S = P + R`, `K = P S^-1`, `x += K y` (heading wrapped), `P <- (I - K) P`.
//! When `S` is singular (`det S <= `[`SINGULAR_DET`], which happens when `Q = R = 0` collapses
//! `P` after the first update), `1e-6 I` is added to `S` first, so the gain is about 0 and the
//! estimate never NaN. A tick without a measurement keeps the prediction. Initial
//! `P = diag(0.05^2, 0.05^2, (5 deg)^2)`.
//!
//! **Dead reckoning.** The prediction alone; the controller receives the tick's pose
//! measurement, which in the seed's model is the odometry plus the measurement noise
//! ([`Estimator::measured`]), or the odometry itself on a tick without one.

use nalgebra::Matrix3;

use crate::config::{EstimatorKind, ProblemConfig};
use crate::math::{Pose, Wheels};
use crate::model::params::PhysParams;
use crate::model::sensors::Readings;
use crate::real::Real;

/// `det S` at or below which `S` is treated as singular. A covariance collapsed by a perfect
/// measurement leaves only round-off (det ~ 1e-55); any physically meaningful measurement
/// noise (std >= 1e-8 m) keeps det S far above this.
pub const SINGULAR_DET: f64 = 1e-40;
/// Regularisation added to a singular `S`.
pub const SINGULAR_REG: f64 = 1e-6;

/// A symmetric 3x3 matrix, upper triangle `[a00, a01, a02, a11, a12, a22]`: the EKF's
/// covariances, kept exactly symmetric and multiplied without the zeros of `F` and `H = I`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sym3<T = f64>(pub [T; 6]);

impl Sym3 {
    pub const fn diagonal(d: [f64; 3]) -> Self {
        Self([d[0], 0.0, 0.0, d[1], 0.0, d[2]])
    }

    /// The full matrix.
    pub fn to_matrix(self) -> Matrix3<f64> {
        let [a, b, c, d, e, f] = self.0;
        Matrix3::new(a, b, c, b, d, e, c, e, f)
    }
}

impl<T: Real> Sym3<T> {
    /// A constant matrix of this scalar.
    pub fn lift(m: Sym3) -> Self {
        Self(m.0.map(T::cst))
    }

    /// The values.
    pub fn re(&self) -> Sym3 {
        Sym3(self.0.map(|v| v.re()))
    }

    /// `F P F^T` for `F = [[1, 0, f02], [0, 1, f12], [0, 0, 1]]`.
    #[inline]
    pub fn propagate(self, f02: T, f12: T) -> Self {
        let [p00, p01, p02, p11, p12, p22] = self.0;
        let m02 = p02 + f02 * p22;
        let m12 = p12 + f12 * p22;
        Self([
            p00 + f02 * p02 + f02 * m02,
            p01 + f02 * p12 + f12 * m02,
            m02,
            p11 + f12 * p12 + f12 * m12,
            m12,
            p22,
        ])
    }

    #[inline]
    pub fn add_diagonal(self, d: [T; 3]) -> Self {
        let mut a = self.0;
        a[0] += d[0];
        a[3] += d[1];
        a[5] += d[2];
        Self(a)
    }

    /// `self + other`.
    #[inline]
    pub fn plus(self, other: Self) -> Self {
        let mut a = self.0;
        for (x, y) in a.iter_mut().zip(other.0) {
            *x += y;
        }
        Self(a)
    }

    /// Cofactors (the adjugate, also symmetric) and the determinant.
    #[inline]
    pub fn adjugate(self) -> (Self, T) {
        let [s00, s01, s02, s11, s12, s22] = self.0;
        let c00 = s11 * s22 - s12 * s12;
        let c01 = s02 * s12 - s01 * s22;
        let c02 = s01 * s12 - s02 * s11;
        let c11 = s00 * s22 - s02 * s02;
        let c12 = s01 * s02 - s00 * s12;
        let c22 = s00 * s11 - s01 * s01;
        let det = s00 * c00 + s01 * c01 + s02 * c02;
        (Self([c00, c01, c02, c11, c12, c22]), det)
    }

    #[inline]
    pub fn row(&self, i: usize) -> [T; 3] {
        let [a, b, c, d, e, f] = self.0;
        match i {
            0 => [a, b, c],
            1 => [b, d, e],
            _ => [c, e, f],
        }
    }
}

/// The EKF's measurement update with `H = I`, the one definition for the estimator and for
/// the identification's likelihood ([`crate::analysis::identify`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasurementUpdate<T = f64> {
    /// The posterior pose (heading wrapped) and covariance `P - K P`.
    pub pose: Pose<T>,
    pub p: Sym3<T>,
    /// The correction `K y`.
    pub dx: [T; 3],
    /// The innovation `z - prior` (angle wrapped) and its covariance `S = P + R` as used
    /// (regularised when singular), with `adj S` and `det S`.
    pub y: [T; 3],
    pub s: Sym3<T>,
    pub adj: Sym3<T>,
    pub det: T,
    /// `det S` before any regularisation.
    pub det_raw: T,
}

impl<T: Real> Sym3<T> {
    /// The update of this prior covariance with measurement `z` of noise `R = diag(r)`:
    /// `S = P + R` (plus [`SINGULAR_REG`] `I` when `det S <= `[`SINGULAR_DET`]), `K = P S^-1
    /// = P adj(S) / det(S)`, `x = prior + K y`, `P <- (I - K) P` (only the upper triangle).
    #[inline]
    pub fn measurement_update(self, r: [T; 3], prior: Pose<T>, z: Pose<T>) -> MeasurementUpdate<T> {
        let p = self;
        let mut s = p.add_diagonal(r);
        let (mut adj, mut det) = s.adjugate();
        let det_raw = det;
        if !(det.re().abs() > SINGULAR_DET && det.re().is_finite()) {
            s = s.add_diagonal([T::cst(SINGULAR_REG); 3]);
            (adj, det) = s.adjugate();
        }
        let inv_det = det.recip();
        let mut k = [[T::cst(0.0); 3]; 3];
        for (i, ki) in k.iter_mut().enumerate() {
            let pi = p.row(i);
            for (j, kij) in ki.iter_mut().enumerate() {
                let aj = adj.row(j);
                *kij = (pi[0] * aj[0] + pi[1] * aj[1] + pi[2] * aj[2]) * inv_det;
            }
        }
        let y = [
            z.x - prior.x,
            z.y - prior.y,
            (z.theta - prior.theta).wrap_angle(),
        ];
        let dx = k.map(|ki| ki[0] * y[0] + ki[1] * y[1] + ki[2] * y[2]);
        let pose = Pose::new(
            prior.x + dx[0],
            prior.y + dx[1],
            (prior.theta + dx[2]).wrap_angle(),
        );
        let kp = |i: usize, j: usize| {
            let pj = p.row(j);
            k[i][0] * pj[0] + k[i][1] * pj[1] + k[i][2] * pj[2]
        };
        let [p00, p01, p02, p11, p12, p22] = p.0;
        let post = Sym3([
            p00 - kp(0, 0),
            p01 - kp(0, 1),
            p02 - kp(0, 2),
            p11 - kp(1, 1),
            p12 - kp(1, 2),
            p22 - kp(2, 2),
        ]);
        MeasurementUpdate {
            pose,
            p: post,
            dx,
            y,
            s,
            adj,
            det,
            det_raw,
        }
    }
}

/// The estimator's fixed parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimator<T = f64> {
    kind: EstimatorKind,
    wheel_radius: T,
    /// `r / L` of the estimator's model.
    r_over_l: T,
    dt: f64,
    /// Diagonal of Q.
    q: [T; 3],
    /// Diagonal of R.
    r: [T; 3],
}

/// The estimator's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorState<T = f64> {
    /// The internal estimate after the last update.
    pub pose: Pose<T>,
    /// `(sin, cos)` of `pose.theta`.
    pub sin_cos: (T, T),
    /// Covariance (EKF only; NaN for dead reckoning).
    pub p: Sym3<T>,
}

/// What one estimator update produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorOutput<T = f64> {
    /// The pose the controller uses this tick.
    pub estimate: Pose<T>,
    /// `(sin, cos)` of its heading.
    pub estimate_sin_cos: (T, T),
    /// Encoder wheel speeds.
    pub u_hat: Wheels<T>,
    /// `det S` before regularisation (NaN for dead reckoning and for a tick without a pose
    /// measurement).
    pub det_s: T,
}

/// Initial covariance `diag(0.05^2, 0.05^2, (5 deg)^2)`.
pub fn initial_covariance() -> Sym3 {
    let a = 5f64.to_radians();
    Sym3::diagonal([0.05 * 0.05, 0.05 * 0.05, a * a])
}

impl Estimator {
    pub fn from_config(cfg: &ProblemConfig) -> Self {
        Self::from_params(&PhysParams::from_config(cfg), cfg)
    }
}

impl<T: Real> Estimator<T> {
    /// The estimator of `params` (its kind and time step from `cfg`).
    pub fn from_params(params: &PhysParams<T>, cfg: &ProblemConfig) -> Self {
        let p = params;
        Self {
            kind: cfg.estimator.kind,
            wheel_radius: p.est_wheel_radius,
            r_over_l: p.est_wheel_radius / p.est_base_diameter,
            dt: cfg.time_step,
            q: [
                p.proc_pos_std * p.proc_pos_std,
                p.proc_pos_std * p.proc_pos_std,
                p.proc_theta_std * p.proc_theta_std,
            ],
            r: [
                p.noise_pos * p.noise_pos,
                p.noise_pos * p.noise_pos,
                p.noise_angle * p.noise_angle,
            ],
        }
    }

    pub fn kind(&self) -> EstimatorKind {
        self.kind
    }

    /// The state at the start of an episode.
    pub fn initial_state(&self, start: Pose<T>) -> EstimatorState<T> {
        EstimatorState {
            pose: start,
            sin_cos: start.theta.sin_cos(),
            p: match self.kind {
                EstimatorKind::Kf => Sym3::lift(initial_covariance()),
                EstimatorKind::Dr => Sym3([T::cst(f64::NAN); 6]),
            },
        }
    }

    /// The prediction from encoder speeds `u_hat` with the heading before the update (the
    /// heading not wrapped), and the body speed `v` it used.
    #[inline(always)]
    fn predict(&self, st: &EstimatorState<T>, u_hat: Wheels<T>) -> (Pose<T>, T) {
        let dt = self.dt;
        let v = self.wheel_radius * (u_hat.r + u_hat.l) * 0.5;
        let omega = self.r_over_l * (u_hat.r - u_hat.l);
        let (sin, cos) = st.sin_cos;
        let prior = Pose::new(
            st.pose.x + v * cos * dt,
            st.pose.y + v * sin * dt,
            st.pose.theta + omega * dt,
        );
        (prior, v)
    }

    /// What the pose sensor measures under this estimator at the tick whose encoder speeds are
    /// `u_hat`: the true pose `truth` (EKF) or, the seed's dead reckoning, the odometry (the
    /// pose the update from `u_hat` will reach). See [`crate::model::sensors`].
    #[inline]
    pub fn measured(&self, st: &EstimatorState<T>, u_hat: Wheels<T>, truth: &Pose<T>) -> Pose<T> {
        match self.kind {
            EstimatorKind::Kf => *truth,
            EstimatorKind::Dr => {
                let (prior, _) = self.predict(st, u_hat);
                Pose::new(prior.x, prior.y, prior.theta.wrap_angle())
            }
        }
    }

    /// One update from a tick's readings: the prediction from the encoder speeds, then (EKF)
    /// the measurement update with the pose measurement, if the tick has one.
    ///
    /// Dead reckoning keeps the odometry; the controller is given the tick's pose measurement
    /// if there is one (the seed's model, where that measurement is the odometry seen through
    /// the pose sensor's noise), else the odometry.
    #[inline]
    pub fn update(&self, st: &mut EstimatorState<T>, readings: &Readings<T>) -> EstimatorOutput<T> {
        let u_hat = readings.encoders;
        let (prior, v) = self.predict(st, u_hat);
        let nan = T::cst(f64::NAN);
        match self.kind {
            EstimatorKind::Dr => {
                st.pose = Pose::new(prior.x, prior.y, prior.theta.wrap_angle());
                st.sin_cos = st.pose.theta.sin_cos();
                let (estimate, estimate_sin_cos) = match readings.pose {
                    Some(z) => (z, z.theta.sin_cos()),
                    None => (st.pose, st.sin_cos),
                };
                EstimatorOutput {
                    estimate,
                    estimate_sin_cos,
                    u_hat,
                    det_s: nan,
                }
            }
            EstimatorKind::Kf => {
                let dt = self.dt;
                let (sin, cos) = st.sin_cos;
                let p =
                    st.p.propagate(-v * sin * dt, v * cos * dt)
                        .add_diagonal(self.q);
                let Some(z) = readings.pose else {
                    st.pose = Pose::new(prior.x, prior.y, prior.theta.wrap_angle());
                    st.sin_cos = st.pose.theta.sin_cos();
                    st.p = p;
                    return EstimatorOutput {
                        estimate: st.pose,
                        estimate_sin_cos: st.sin_cos,
                        u_hat,
                        det_s: nan,
                    };
                };
                let u = p.measurement_update(self.r, prior, z);
                st.pose = u.pose;
                st.sin_cos = st.pose.theta.sin_cos();
                st.p = u.p;
                let (det_s, dx) = (u.det_raw, u.dx);
                if !st.p.0.iter().all(|v| v.re().is_finite())
                    || !dx.iter().all(|v| v.re().is_finite())
                {
                    // Cannot happen for finite inputs; never let NaN reach the controller.
                    *st = self.initial_state(prior);
                }
                EstimatorOutput {
                    estimate: st.pose,
                    estimate_sin_cos: st.sin_cos,
                    u_hat,
                    det_s,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::robot::{Robot, RobotState};
    use rand::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    fn est(kind: EstimatorKind, noise: f64) -> Estimator {
        Estimator {
            kind,
            wheel_radius: 0.02,
            r_over_l: 0.2,
            dt: 0.01,
            q: [1e-4, 1e-4, 1e-4],
            r: [noise * noise; 3],
        }
    }

    fn robot(r: f64) -> Robot {
        Robot::new(r, 0.1, 50.0, 0.0, (0.0, 0.0), 0.01)
    }

    /// Noiseless encoders and a pose measurement of `truth` with noise `noise`.
    fn readings(u: Wheels, truth: &Pose, noise: f64, rng: &mut impl rand::Rng) -> Readings {
        use rand::RngExt;
        let mut n = || noise * rng.sample::<f64, _>(rand_distr::StandardNormal);
        Readings {
            encoders: u,
            pose: Some(Pose::new(
                truth.x + n(),
                truth.y + n(),
                crate::math::wrap_angle(truth.theta + n()),
            )),
        }
    }

    /// Drive the robot on an arc and feed the estimator; returns the worst estimate error.
    fn track(e: &Estimator, rb: &Robot, noise: f64, seed: u64) -> f64 {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut s = RobotState::default();
        let mut st = e.initial_state(Pose::default());
        let mut worst: f64 = 0.0;
        let wrap_angle = crate::math::wrap_angle;
        for k in 0..500 {
            let mut r = readings(s.wheels, &s.pose, noise, &mut rng);
            if e.kind() == EstimatorKind::Dr {
                r.pose = None;
            }
            let out = e.update(&mut st, &r);
            for v in [out.estimate.x, out.estimate.y, out.estimate.theta] {
                assert!(v.is_finite());
            }
            worst = worst.max((out.estimate.x - s.pose.x).hypot(out.estimate.y - s.pose.y));
            worst = worst.max(wrap_angle(out.estimate.theta - s.pose.theta).abs());
            let cmd = Wheels::new(30.0, 20.0 + (k as f64 * 0.01).sin());
            rb.step(&mut s, cmd, &mut rng);
        }
        worst
    }

    #[test]
    fn perfect_model_without_noise_tracks_truth() {
        for kind in [EstimatorKind::Kf, EstimatorKind::Dr] {
            let worst = track(&est(kind, 0.0), &robot(0.02), 0.0, 1);
            assert!(worst < 1e-12, "{kind:?}: {worst}");
        }
    }

    #[test]
    fn singular_s_gives_zero_gain_not_nan() {
        // Q = R = 0: after the first update P collapses and S is singular from then on.
        let mut e = est(EstimatorKind::Kf, 0.0);
        e.q = [0.0; 3];
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let mut st = e.initial_state(Pose::default());
        let first = e.update(
            &mut st,
            &readings(Wheels::ZERO, &Pose::new(0.1, 0.0, 0.0), 0.0, &mut rng),
        );
        assert!(first.det_s > 0.0);
        assert!((first.estimate.x - 0.1).abs() < 1e-12); // K = I on the first update
        let out = e.update(
            &mut st,
            &readings(Wheels::ZERO, &Pose::new(0.5, 0.5, 1.0), 0.0, &mut rng),
        );
        assert!(out.det_s.abs() <= SINGULAR_DET);
        // Gain ~ 0: the estimate stays at the prediction and ignores the measurement.
        assert!((out.estimate.x - 0.1).abs() < 1e-9, "{:?}", out.estimate);
        assert!(st.p.0.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn a_tick_without_a_measurement_predicts_only() {
        let e = est(EstimatorKind::Kf, 0.01);
        let mut st = e.initial_state(Pose::default());
        let u = Wheels::new(10.0, 5.0);
        let before = st.p;
        let out = e.update(
            &mut st,
            &Readings {
                encoders: u,
                pose: None,
            },
        );
        // The prediction alone: the odometry (what dead reckoning reaches from the same state).
        let dr = est(EstimatorKind::Dr, 0.0);
        let odometry = dr.measured(&dr.initial_state(Pose::default()), u, &Pose::default());
        assert_eq!(out.estimate, odometry);
        assert!(out.estimate.x > 0.0);
        assert!(out.det_s.is_nan());
        assert!(st.p.0[0] > before.0[0]);
    }

    #[test]
    fn symmetric_algebra_matches_nalgebra() {
        let p = Sym3([0.3, 0.01, -0.02, 0.2, 0.05, 0.4]);
        let f = Matrix3::new(1.0, 0.0, 0.7, 0.0, 1.0, -0.3, 0.0, 0.0, 1.0);
        let full = f * p.to_matrix() * f.transpose();
        assert!((p.propagate(0.7, -0.3).to_matrix() - full).amax() < 1e-15);
        let (adj, det) = p.adjugate();
        let inv = p.to_matrix().try_inverse().unwrap();
        assert!((det - p.to_matrix().determinant()).abs() < 1e-15);
        assert!((adj.to_matrix() / det - inv).amax() < 1e-12);
    }

    #[test]
    fn ekf_beats_dead_reckoning_with_model_error() {
        // Estimator believes r = 0.02, the robot has 0.021: dead reckoning drifts, the EKF
        // corrects with (noisy) pose measurements.
        let rb = robot(0.021);
        let dr = track(&est(EstimatorKind::Dr, 0.0), &rb, 0.0, 2);
        let kf = track(&est(EstimatorKind::Kf, 0.01), &rb, 0.01, 2);
        assert!(dr > 0.05, "{dr}");
        assert!(kf < 0.05, "{kf}");
    }
}

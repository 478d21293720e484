//! The robot's sensors, as the simulated plant draws them from the truth (what a real robot's
//! hardware measures instead): the readings of one tick.
//!
//! **Encoders.** They read the motor outputs `u` of the previous tick (before slip) as angle
//! increments `dphi = u dt + N(0, enc_angle_noise^2)`, so `u_hat = dphi / dt`.
//!
//! **Pose.** A measurement of `q` plus `N(0, diag(noise_pos^2, noise_pos^2,
//! noise_angle^2))`, the heading wrapped. With the EKF, `q` is the true pose. With dead
//! reckoning (the seed's model), `q` is the robot's own odometry: its controller is given the
//! dead-reckoned pose seen through the pose sensor's noise.
//!
//! The noise is the sensors' true noise (a problem's `sensors:` section where it has one, else
//! the estimator's own figures) and is reparameterized, `n = sigma z`, so that it has
//! derivatives in the noise levels with the draws held fixed. Every tick draws five normals in
//! this order: two encoders, then three pose components.

use rand::{Rng, RngExt};
use rand_distr::StandardNormal;

use crate::config::ProblemConfig;
use crate::math::{Pose, Wheels};
use crate::model::params::PhysParams;
use crate::real::Real;

/// What a robot's sensors give the onboard stack at one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Readings<T = f64> {
    /// Encoder wheel speeds `(u_hat_r, u_hat_l)`, rad/s: the motor outputs over the last tick.
    pub encoders: Wheels<T>,
    /// The pose measurement of this tick, or `None` (a dropped frame, a slower sensor): the
    /// filter then predicts only.
    pub pose: Option<Pose<T>>,
}

/// The sensors' noise levels (true, as drawn).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensors<T = f64> {
    /// Encoder speed noise std, `enc_angle_noise / dt`.
    enc_speed_std: T,
    noise_pos: T,
    noise_angle: T,
}

impl Sensors {
    pub fn from_config(cfg: &ProblemConfig) -> Self {
        Self::from_params(&PhysParams::from_config(cfg), cfg)
    }
}

impl<T: Real> Sensors<T> {
    /// The sensors of `params` (the true noise, [`PhysParams::true_noise`]).
    pub fn from_params(params: &PhysParams<T>, cfg: &ProblemConfig) -> Self {
        let [enc, pos, angle] = params.true_noise();
        Self {
            enc_speed_std: enc / cfg.time_step,
            noise_pos: pos,
            noise_angle: angle,
        }
    }

    /// The encoder speeds of motor outputs `u`; draws two normals.
    #[inline]
    pub fn encoders<R: Rng + ?Sized>(&self, u: Wheels<T>, rng: &mut R) -> Wheels<T> {
        let n_r: f64 = rng.sample(StandardNormal);
        let n_l: f64 = rng.sample(StandardNormal);
        Wheels::new(
            u.r + self.enc_speed_std * n_r,
            u.l + self.enc_speed_std * n_l,
        )
    }

    /// A measurement of pose `q`; draws three normals.
    #[inline]
    pub fn pose<R: Rng + ?Sized>(&self, q: &Pose<T>, rng: &mut R) -> Pose<T> {
        let m: [f64; 3] = [
            rng.sample(StandardNormal),
            rng.sample(StandardNormal),
            rng.sample(StandardNormal),
        ];
        Pose::new(
            q.x + self.noise_pos * m[0],
            q.y + self.noise_pos * m[1],
            (q.theta + self.noise_angle * m[2]).wrap_angle(),
        )
    }
}

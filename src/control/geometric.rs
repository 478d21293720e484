//! Geometric pose controller with wheel-speed PI loops.
//!
//! From the estimate `(x, y, th)` and the reference `(x_d, y_d, th_d, v_d, omega_d)`, the
//! tracking error in the robot frame is
//! `e_x = cos th (x_d - x) + sin th (y_d - y)`, `e_y = -sin th (x_d - x) + cos th (y_d - y)`,
//! `e_th = wrap(th_d - th)`, and the body command is
//!
//! `v = v_d cos e_th + kx e_x`,
//! `omega = omega_d + ky v_d e_y + ktheta e_th + ktheta v_d sin e_th`.
//!
//! With the estimator's model (wheel radius `r`, base diameter `L`) the desired wheel speeds
//! are `u_r* = (v + omega L/2) / r`, `u_l* = (v - omega L/2) / r`. Each wheel then has a PI
//! loop on the encoder speed `u_hat`: `e = u* - u_hat`, `I += e dt` (before it is used, no
//! anti-windup), `u = u* + kp e + ki I`, clipped to `+-max_wheel_speed`.

use crate::config::ProblemConfig;
use crate::math::{Pose, Wheels};
pub use crate::model::params::ControlGains;
use crate::model::params::PhysParams;
use crate::model::planner::RefSample;
use crate::real::Real;

/// The controller's fixed parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Controller<T = f64> {
    /// `1 / r` with the estimator's wheel radius (the controller's model of the robot).
    inv_wheel_radius: T,
    base_diameter: T,
    max_wheel_speed: f64,
    dt: f64,
}

/// The PI integrators.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PiState<T = f64> {
    pub ir: T,
    pub il: T,
}

/// Tracking error of `pose` against `reference`, in the frame of `pose`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingError<T = f64> {
    pub ex: T,
    pub ey: T,
    pub etheta: T,
    /// `sin e_th`, `cos e_th`.
    pub sin_e: T,
    pub cos_e: T,
}

impl<T: Real> TrackingError<T> {
    #[inline]
    pub fn new(pose: &Pose<T>, reference: &RefSample) -> Self {
        Self::with_sin_cos(pose, pose.theta.sin_cos(), reference)
    }

    /// As [`TrackingError::new`] with `(sin th, cos th)` of the pose already known; the sine
    /// and cosine of `e_th` come from the angle-difference identities (no further trig).
    #[inline]
    pub fn with_sin_cos(pose: &Pose<T>, (s, c): (T, T), reference: &RefSample) -> Self {
        let dx = pose.x.sub_from(reference.x);
        let dy = pose.y.sub_from(reference.y);
        let (sr, cr) = (reference.sin_theta, reference.cos_theta);
        Self {
            ex: c * dx + s * dy,
            ey: -s * dx + c * dy,
            etheta: pose.theta.sub_from(reference.theta).wrap_angle(),
            sin_e: c * sr - s * cr,
            cos_e: c * cr + s * sr,
        }
    }
}

impl Controller {
    /// A controller with the model `wheel_radius`, `base_diameter`.
    pub fn new(wheel_radius: f64, base_diameter: f64, max_wheel_speed: f64, dt: f64) -> Self {
        Self::with(wheel_radius, base_diameter, max_wheel_speed, dt)
    }

    pub fn from_config(cfg: &ProblemConfig) -> Self {
        Self::from_params(&PhysParams::from_config(cfg), cfg)
    }
}

impl<T: Real> Controller<T> {
    /// [`Controller::new`] over any scalar.
    pub fn with(wheel_radius: T, base_diameter: T, max_wheel_speed: f64, dt: f64) -> Self {
        Self {
            inv_wheel_radius: wheel_radius.recip(),
            base_diameter,
            max_wheel_speed,
            dt,
        }
    }

    /// The controller of `params` (the estimator's model of the robot).
    pub fn from_params(params: &PhysParams<T>, cfg: &ProblemConfig) -> Self {
        Self::with(
            params.est_wheel_radius,
            params.est_base_diameter,
            cfg.robot.max_wheel_speed,
            cfg.time_step,
        )
    }

    /// The wheel-speed limit commands are clipped to.
    pub fn max_wheel_speed(&self) -> f64 {
        self.max_wheel_speed
    }

    /// The body command `(v, omega)` of the pose law.
    #[inline]
    pub fn body_command(
        gains: &ControlGains<T>,
        err: &TrackingError<T>,
        reference: &RefSample,
    ) -> (T, T) {
        let v = err.cos_e * reference.v + gains.kx * err.ex;
        let omega = gains.ky * reference.v * err.ey
            + reference.omega
            + gains.ktheta * err.etheta
            + gains.ktheta * reference.v * err.sin_e;
        (v, omega)
    }

    /// Wheel commands for this tick from the estimate (with its `(sin, cos)` of the heading);
    /// advances the integrators.
    #[inline]
    pub fn command(
        &self,
        gains: &ControlGains<T>,
        pi: &mut PiState<T>,
        estimate: &Pose<T>,
        est_sin_cos: (T, T),
        reference: &RefSample,
        u_hat: Wheels<T>,
    ) -> Wheels<T> {
        let err = TrackingError::with_sin_cos(estimate, est_sin_cos, reference);
        let (v, omega) = Self::body_command(gains, &err, reference);
        let half = omega * 0.5 * self.base_diameter;
        let ur_d = (v + half) * self.inv_wheel_radius;
        let ul_d = (v - half) * self.inv_wheel_radius;
        self.wheel_loops(gains, pi, Wheels::new(ur_d, ul_d), u_hat)
    }

    /// The wheel PI loops alone: the command that tracks the wheel-speed reference `u_star`
    /// on the encoder speeds `u_hat` (`e = u* - u_hat`, `I += e dt`, `u = u* + kp e + ki I`),
    /// clipped; advances the integrators. The inner loops of [`Controller::command`], and of
    /// cascaded MPC (`controller.mpc.inner: pi`).
    #[inline]
    pub fn wheel_loops(
        &self,
        gains: &ControlGains<T>,
        pi: &mut PiState<T>,
        u_star: Wheels<T>,
        u_hat: Wheels<T>,
    ) -> Wheels<T> {
        let (ur_d, ul_d) = (u_star.r, u_star.l);
        let er = ur_d - u_hat.r;
        let el = ul_d - u_hat.l;
        pi.ir += er * self.dt;
        pi.il += el * self.dt;
        Wheels::new(
            ur_d + gains.kp_r * er + gains.ki_r * pi.ir,
            ul_d + gains.kp_l * el + gains.ki_l * pi.il,
        )
        .clip(self.max_wheel_speed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Gains;

    fn g() -> ControlGains {
        GAINS.into()
    }

    fn ctrl() -> Controller {
        Controller::new(0.015, 0.09, 150.0, 0.01)
    }
    const GAINS: Gains = Gains {
        kx: 5.0,
        ky: 4.0,
        ktheta: 3.0,
        kp_r: 0.4,
        kp_l: 0.5,
        ki_r: 0.2,
        ki_l: 0.3,
    };

    /// A reference sample with its cached sine and cosine.
    fn rs(mut r: RefSample) -> RefSample {
        (r.sin_theta, r.cos_theta) = r.theta.sin_cos();
        r
    }

    #[test]
    fn on_the_reference_it_feeds_forward() {
        let r = rs(RefSample {
            x: 1.0,
            y: 2.0,
            theta: 0.3,
            v: 0.5,
            omega: 0.2,
            ..Default::default()
        });
        let pose = Pose::new(1.0, 2.0, 0.3);
        let c = ctrl();
        // Encoders already at the feed-forward speeds: the PI loops add nothing.
        let ur = (0.5 + 0.2 * 0.045) / 0.015;
        let ul = (0.5 - 0.2 * 0.045) / 0.015;
        let mut pi = PiState::default();
        let u = c.command(
            &g(),
            &mut pi,
            &pose,
            pose.theta.sin_cos(),
            &r,
            Wheels::new(ur, ul),
        );
        assert!((u.r - ur).abs() < 1e-12 && (u.l - ul).abs() < 1e-12);
        assert_eq!(pi, PiState::default());
    }

    #[test]
    fn error_in_robot_frame_and_pi_loop() {
        // Robot facing +y, reference 1 m ahead of it: e_x = 1, e_y = 0.
        let r = rs(RefSample {
            x: 0.0,
            y: 1.0,
            theta: std::f64::consts::FRAC_PI_2,
            ..Default::default()
        });
        let pose = Pose::new(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let e = TrackingError::new(&pose, &r);
        assert!((e.ex - 1.0).abs() < 1e-12 && e.ey.abs() < 1e-12 && e.etheta == 0.0);
        let (v, w) = Controller::body_command(&g(), &e, &r);
        assert_eq!((v, w), (5.0, 0.0));
        let c = ctrl();
        let mut pi = PiState::default();
        let u = c.command(&g(), &mut pi, &pose, pose.theta.sin_cos(), &r, Wheels::ZERO);
        let ud = 5.0 / 0.015;
        assert!((pi.ir - ud * 0.01).abs() < 1e-12);
        // ud + kp ud + ki ud dt = 390 > 150: clipped.
        assert_eq!(u, Wheels::new(150.0, 150.0));
        // A reference to the left turns left (omega > 0) through k_y v_d e_y.
        let r2 = rs(RefSample {
            x: 0.0,
            y: 0.1,
            v: 1.0,
            ..Default::default()
        });
        let e2 = TrackingError::new(&Pose::default(), &r2);
        let (_, w2) = Controller::body_command(&g(), &e2, &r2);
        assert!((w2 - 4.0 * 0.1).abs() < 1e-12);
    }

    #[test]
    fn heading_error_is_wrapped() {
        let r = rs(RefSample {
            theta: 3.0,
            ..Default::default()
        });
        let pose = Pose::new(0.0, 0.0, -3.0);
        let e = TrackingError::new(&pose, &r);
        assert!((e.etheta - (6.0 - std::f64::consts::TAU)).abs() < 1e-12);
    }
}

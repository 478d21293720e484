//! The true robot: saturation, first-order motor lag, multiplicative slip, kinematics.
//!
//! Per tick, with command `u_c` (already clipped by the controller):
//! 1. `u_c = clip(u_c, +-max_wheel_speed)`;
//! 2. motor lag `u <- alpha u + (1 - alpha) u_c`, `alpha = exp(-dt / tau)` (`alpha = 0` when
//!    `tau < 1e-3`); `u` is the motor output the encoders see;
//! 3. slip `u_s = u (1 - eps)`, `eps ~ U[-slip, slip]` per wheel;
//! 4. `v = r (u_s,r + u_s,l) / 2`, `omega = r (u_s,r - u_s,l) / L` with the robot's own `r`, `L`;
//!    `x += v cos th dt`, `y += v sin th dt` (heading before the update), `th <- wrap(th + omega dt)`.

use rand::{Rng, RngExt};

use crate::config::ProblemConfig;
use crate::math::{sin_cos, wrap_angle, Pose, Wheels};

/// Time constants below this are treated as no lag.
pub const MIN_TIME_CONSTANT: f64 = 1e-3;

/// The robot's fixed parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Robot {
    wheel_radius: f64,
    /// `r / L`.
    r_over_l: f64,
    max_wheel_speed: f64,
    /// `exp(-dt / tau)`, or 0.
    alpha: f64,
    slip_r: f64,
    slip_l: f64,
    dt: f64,
}

/// The robot's state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotState {
    pub pose: Pose,
    /// Motor output, before slip.
    pub wheels: Wheels,
}

/// Body speeds the robot achieved in one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BodySpeed {
    pub v: f64,
    pub omega: f64,
}

/// `exp(-dt / tau)`, or 0 below [`MIN_TIME_CONSTANT`].
pub fn lag_alpha(dt: f64, tau: f64) -> f64 {
    if tau < MIN_TIME_CONSTANT {
        0.0
    } else {
        (-dt / tau).exp()
    }
}

impl Robot {
    /// A robot with wheel radius `r`, base diameter `l`, motor time constant `tau`.
    pub fn new(r: f64, l: f64, max_wheel_speed: f64, tau: f64, slip: (f64, f64), dt: f64) -> Self {
        Self {
            wheel_radius: r,
            r_over_l: r / l,
            max_wheel_speed,
            alpha: lag_alpha(dt, tau),
            slip_r: slip.0,
            slip_l: slip.1,
            dt,
        }
    }

    pub fn from_config(cfg: &ProblemConfig) -> Self {
        let r = &cfg.robot;
        Self::new(
            r.wheel_radius,
            r.base_diameter,
            r.max_wheel_speed,
            r.time_constant,
            (r.slip_r, r.slip_l),
            cfg.time_step,
        )
    }

    /// Advance one tick; draws the two slip factors from `rng` (always, so that the random
    /// stream does not depend on the parameters).
    #[inline]
    pub fn step<R: Rng + ?Sized>(&self, s: &mut RobotState, cmd: Wheels, rng: &mut R) -> BodySpeed {
        let cmd = cmd.clip(self.max_wheel_speed);
        let a = self.alpha;
        s.wheels = Wheels::new(
            a * s.wheels.r + (1.0 - a) * cmd.r,
            a * s.wheels.l + (1.0 - a) * cmd.l,
        );
        let eps_r = self.slip_r * (2.0 * rng.random::<f64>() - 1.0);
        let eps_l = self.slip_l * (2.0 * rng.random::<f64>() - 1.0);
        let ur = s.wheels.r * (1.0 - eps_r);
        let ul = s.wheels.l * (1.0 - eps_l);
        let body = BodySpeed {
            v: self.wheel_radius * (ur + ul) * 0.5,
            omega: self.r_over_l * (ur - ul),
        };
        let (sin, cos) = sin_cos(s.pose.theta);
        s.pose.x += body.v * cos * self.dt;
        s.pose.y += body.v * sin * self.dt;
        s.pose.theta = wrap_angle(s.pose.theta + body.omega * self.dt);
        body
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;

    fn robot(tau: f64, slip: f64) -> Robot {
        Robot::new(0.02, 0.1, 50.0, tau, (slip, slip), 0.001)
    }

    #[test]
    fn constant_wheel_speeds_give_an_arc() {
        // v = 0.02 (30 + 20) / 2 = 0.5 m/s, omega = 0.02 (30 - 20) / 0.1 = 2 rad/s: radius 0.25.
        let rb = robot(0.0, 0.0);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let mut s = RobotState::default();
        let n = 1000; // 1 s
        for _ in 0..n {
            let b = rb.step(&mut s, Wheels::new(30.0, 20.0), &mut rng);
            assert!((b.v - 0.5).abs() < 1e-12 && (b.omega - 2.0).abs() < 1e-12);
        }
        // Forward Euler of the arc x = R sin(w t), y = R (1 - cos(w t)) converges with dt.
        let (rad, th) = (0.25, 2.0);
        assert!((s.pose.theta - th).abs() < 1e-12);
        assert!((s.pose.x - rad * th.sin()).abs() < 1e-3, "{:?}", s.pose);
        assert!(
            (s.pose.y - rad * (1.0 - th.cos())).abs() < 1e-3,
            "{:?}",
            s.pose
        );
        // Every point of the discrete path lies on a circle of the same radius through the
        // Euler chord formula: check the exact discrete solution instead.
        let (mut x, mut y, mut t) = (0.0f64, 0.0f64, 0.0f64);
        for _ in 0..n {
            x += 0.5 * t.cos() * 0.001;
            y += 0.5 * t.sin() * 0.001;
            t += 2.0 * 0.001;
        }
        assert!((s.pose.x - x).abs() < 1e-12 && (s.pose.y - y).abs() < 1e-12);
    }

    #[test]
    fn straight_line_and_saturation() {
        let rb = robot(0.0, 0.0);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let mut s = RobotState::default();
        for _ in 0..100 {
            rb.step(&mut s, Wheels::new(1e6, 1e6), &mut rng);
        }
        // Saturated at 50 rad/s: 1 m/s for 0.1 s.
        assert_eq!(s.wheels, Wheels::new(50.0, 50.0));
        assert!((s.pose.x - 0.1).abs() < 1e-12 && s.pose.y == 0.0 && s.pose.theta == 0.0);
    }

    #[test]
    fn motor_lag_is_first_order() {
        let tau = 0.05;
        let rb = robot(tau, 0.0);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let mut s = RobotState::default();
        for _ in 0..50 {
            rb.step(&mut s, Wheels::new(10.0, -10.0), &mut rng);
        }
        let expect = 10.0 * (1.0 - (-0.05f64 / tau).exp());
        assert!((s.wheels.r - expect).abs() < 1e-9 && (s.wheels.l + expect).abs() < 1e-9);
        assert_eq!(lag_alpha(0.01, 0.0009), 0.0);
    }

    #[test]
    fn slip_is_bounded_and_seeded() {
        let rb = robot(0.0, 0.3);
        let run = |seed| {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
            let mut s = RobotState::default();
            let mut vs = vec![];
            for _ in 0..200 {
                vs.push(rb.step(&mut s, Wheels::new(10.0, 10.0), &mut rng).v);
            }
            vs
        };
        let a = run(3);
        assert_eq!(a, run(3));
        assert_ne!(a, run(4));
        // v = 0.02 * 10 * (1 - eps) with eps in [-0.3, 0.3].
        assert!(a.iter().all(|v| (0.14 - 1e-12..=0.26 + 1e-12).contains(v)));
        let mean = a.iter().sum::<f64>() / a.len() as f64;
        assert!((mean - 0.2).abs() < 0.01, "{mean}");
    }
}

//! The true robot: saturation, actuation delay, first-order motor lag, multiplicative slip,
//! kinematics.
//!
//! Per tick `k`, with command `u_c` (already clipped by the controller):
//! 1. `u_c = clip(u_c, +-max_wheel_speed)`;
//!    delay of `d` whole ticks (`robot.delay_ticks`, 0 without): the motor's input at tick `k`
//!    is the command of tick `k - d`, and 0 for `k < d` (the robot at rest);
//! 2. motor lag `u <- alpha u + (1 - alpha) u_c`, `alpha = exp(-dt / tau)` (`alpha = 0` when
//!    `tau < 1e-3`); `u` is the motor output the encoders see;
//! 3. slip `u_s = u (1 - eps)`, `eps ~ U[-slip, slip]` per wheel;
//! 4. `v = r (u_s,r + u_s,l) / 2`, `omega = r (u_s,r - u_s,l) / L` with the robot's own `r`, `L`;
//!    `x += v cos th dt`, `y += v sin th dt` (heading before the update), `th <- wrap(th + omega dt)`.

use std::ops::Mul;

use rand::{Rng, RngExt};

use crate::config::ProblemConfig;
use crate::limits::MAX_DELAY_TICKS;
use crate::math::{Pose, Wheels};
use crate::model::params::PhysParams;
use crate::real::Real;

/// Time constants below this are treated as no lag.
pub const MIN_TIME_CONSTANT: f64 = 1e-3;

/// The robot's fixed parameters (over `f64`, or a dual number for derivatives).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Robot<T = f64> {
    wheel_radius: T,
    /// `r / L`.
    r_over_l: T,
    max_wheel_speed: f64,
    /// `exp(-dt / tau)`, or 0.
    alpha: T,
    /// `1 - alpha`.
    beta: T,
    slip_r: T,
    slip_l: T,
    dt: f64,
    /// Actuation delay in ticks, at most [`MAX_DELAY_TICKS`].
    delay: usize,
}

/// The robot's state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotState<T = f64> {
    pub pose: Pose<T>,
    /// Motor output, before slip.
    pub wheels: Wheels<T>,
    /// The commands in flight (with an actuation delay; untouched without one).
    pub in_flight: InFlight<T>,
}

/// The clipped commands given but not yet applied: a ring of the last `d` commands (a fixed
/// array of [`MAX_DELAY_TICKS`], so that the state stays `Copy` and allocation-free). All
/// zeros at rest: until the first command arrives the motor's input is 0.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct InFlight<T = f64> {
    slots: [Wheels<T>; MAX_DELAY_TICKS],
    /// The oldest command's slot (in `0..d`).
    head: usize,
}

impl<T: Real> InFlight<T> {
    /// Give `cmd` and take the command of `d` ticks ago (`1 <= d <= MAX_DELAY_TICKS`).
    #[inline]
    fn exchange(&mut self, cmd: Wheels<T>, d: usize) -> Wheels<T> {
        let out = std::mem::replace(&mut self.slots[self.head], cmd);
        self.head += 1;
        if self.head >= d {
            self.head = 0;
        }
        out
    }
}

/// Body speeds the robot achieved in one tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BodySpeed<T = f64> {
    pub v: T,
    pub omega: T,
}

/// `exp(-dt / tau)`, or 0 below [`MIN_TIME_CONSTANT`].
pub fn lag_alpha<T: Real>(dt: f64, tau: T) -> T {
    if tau.re() < MIN_TIME_CONSTANT {
        T::cst(0.0)
    } else {
        (-tau.div_from(dt)).exp()
    }
}

/// One tick of first-order motor lag: `alpha u + (1 - alpha) u_c` (`beta = 1 - alpha`). The
/// parameters may be of another scalar than the state (constants `f64` for dual-number
/// states: MPC's Jacobians).
#[inline(always)]
pub fn motor_lag<T, P>(u: Wheels<T>, cmd: Wheels<T>, alpha: P, beta: P) -> Wheels<T>
where
    T: Real + Mul<P, Output = T>,
    P: Copy,
{
    Wheels::new(u.r * alpha + cmd.r * beta, u.l * alpha + cmd.l * beta)
}

/// The command that takes the motor outputs from `u` to `u_next` in one tick of
/// [`motor_lag`]: `(u_next - alpha u) / beta` (`u_next` if `beta` is not positive).
#[inline]
pub fn motor_lag_input(u: Wheels, u_next: Wheels, alpha: f64, beta: f64) -> Wheels {
    if beta <= 0.0 {
        return u_next;
    }
    Wheels::new(
        (u_next.r - alpha * u.r) / beta,
        (u_next.l - alpha * u.l) / beta,
    )
}

/// The wheel speeds of body speeds `(v, omega)` (the inverse of [`kinematics`]'s body speeds):
/// `u_r = (v + omega L / 2) / r`, `u_l = (v - omega L / 2) / r`, with `1 / r` and `L` given.
#[inline(always)]
pub fn wheel_speeds<T: Real>(v: T, omega: T, inv_wheel_radius: T, base_diameter: T) -> Wheels<T> {
    let half = omega * 0.5 * base_diameter;
    Wheels::new((v + half) * inv_wheel_radius, (v - half) * inv_wheel_radius)
}

/// The diff-drive kinematics of one tick from the wheel speeds after slip: body speeds with
/// wheel radius `r` and `r / L`, and forward Euler with the heading before the update.
/// The parameters may be of another scalar than the state, as in [`motor_lag`].
#[inline(always)]
pub fn kinematics<T, P>(
    pose: &mut Pose<T>,
    u: Wheels<T>,
    r: P,
    r_over_l: P,
    dt: f64,
) -> BodySpeed<T>
where
    T: Real + Mul<P, Output = T>,
    P: Copy,
{
    let body = BodySpeed {
        v: (u.r + u.l) * r * 0.5,
        omega: (u.r - u.l) * r_over_l,
    };
    let (sin, cos) = pose.theta.sin_cos();
    pose.x += body.v * cos * dt;
    pose.y += body.v * sin * dt;
    pose.theta = (pose.theta + body.omega * dt).wrap_angle();
    body
}

impl Robot {
    /// A robot with wheel radius `r`, base diameter `l`, motor time constant `tau`.
    pub fn new(r: f64, l: f64, max_wheel_speed: f64, tau: f64, slip: (f64, f64), dt: f64) -> Self {
        Self::with(r, l, max_wheel_speed, tau, slip, dt)
    }

    pub fn from_config(cfg: &ProblemConfig) -> Self {
        Self::from_params(&PhysParams::from_config(cfg), cfg)
    }
}

impl<T: Real> Robot<T> {
    /// [`Robot::new`] over any scalar.
    pub fn with(r: T, l: T, max_wheel_speed: f64, tau: T, slip: (T, T), dt: f64) -> Self {
        let alpha = lag_alpha(dt, tau);
        Self {
            wheel_radius: r,
            r_over_l: r / l,
            max_wheel_speed,
            alpha,
            beta: alpha.sub_from(1.0),
            slip_r: slip.0,
            slip_l: slip.1,
            dt,
            delay: 0,
        }
    }

    /// This robot with an actuation delay of `ticks` whole ticks (at most
    /// [`MAX_DELAY_TICKS`]: more is held there; the schema refuses it before).
    pub fn with_delay(self, ticks: usize) -> Self {
        Self {
            delay: ticks.min(MAX_DELAY_TICKS),
            ..self
        }
    }

    /// The actuation delay in ticks.
    pub fn delay_ticks(&self) -> usize {
        self.delay
    }

    /// The robot of `params` (the rest of `cfg`: wheel-speed limit, time step).
    pub fn from_params(params: &PhysParams<T>, cfg: &ProblemConfig) -> Self {
        Self::with(
            params.wheel_radius,
            params.base_diameter,
            cfg.robot.max_wheel_speed,
            params.time_constant,
            (params.slip_r, params.slip_l),
            cfg.time_step,
        )
        .with_delay(cfg.robot.delay_ticks as usize)
    }

    /// One tick of the model without saturation and slip (slip's mean is none): motor lag,
    /// then kinematics. The prediction of a controller that assumes these parameters (MPC);
    /// with a dual-number state (the parameters constants), its per-tick Jacobians.
    #[inline(always)]
    pub fn predict<S>(&self, s: &mut RobotState<S>, cmd: Wheels<S>) -> BodySpeed<S>
    where
        S: Real + Mul<T, Output = S>,
    {
        s.wheels = motor_lag(s.wheels, cmd, self.alpha, self.beta);
        kinematics(
            &mut s.pose,
            s.wheels,
            self.wheel_radius,
            self.r_over_l,
            self.dt,
        )
    }

    /// Advance one tick; draws the two slip factors from `rng` (always, so that the random
    /// stream does not depend on the parameters). The slip is reparameterized,
    /// `eps = slip * xi` with `xi ~ U[-1, 1]`, so it has derivatives in the half-widths.
    #[inline]
    pub fn step<R: Rng + ?Sized>(
        &self,
        s: &mut RobotState<T>,
        cmd: Wheels<T>,
        rng: &mut R,
    ) -> BodySpeed<T> {
        let mut cmd = cmd.clip(self.max_wheel_speed);
        if self.delay > 0 {
            cmd = s.in_flight.exchange(cmd, self.delay);
        }
        s.wheels = motor_lag(s.wheels, cmd, self.alpha, self.beta);
        let eps_r = self.slip_r * (2.0 * rng.random::<f64>() - 1.0);
        let eps_l = self.slip_l * (2.0 * rng.random::<f64>() - 1.0);
        let slipped = Wheels::new(
            s.wheels.r * eps_r.sub_from(1.0),
            s.wheels.l * eps_l.sub_from(1.0),
        );
        kinematics(
            &mut s.pose,
            slipped,
            self.wheel_radius,
            self.r_over_l,
            self.dt,
        )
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
    fn a_delayed_command_reaches_the_motor_d_ticks_later() {
        let d = 4;
        let late = robot(0.0, 0.0).with_delay(d);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let mut s = RobotState::default();
        let mut out = vec![];
        for k in 0..12 {
            late.step(&mut s, Wheels::new(k as f64, -(k as f64)), &mut rng);
            out.push(s.wheels.r);
        }
        // No lag: the motor's input is the command of d ticks before, 0 at first.
        let expect: Vec<f64> = (0..12).map(|k| (k as f64 - d as f64).max(0.0)).collect();
        assert_eq!(out, expect);
        // Without a delay the state's ring is never touched.
        let mut s0 = RobotState::default();
        robot(0.0, 0.0).step(&mut s0, Wheels::new(1.0, 1.0), &mut rng);
        assert_eq!(s0.in_flight, InFlight::default());
        assert_eq!(
            robot(0.0, 0.0).with_delay(99).delay_ticks(),
            MAX_DELAY_TICKS
        );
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

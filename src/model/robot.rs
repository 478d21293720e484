//! The true robot: saturation, actuation delay, first- or second-order motor, multiplicative
//! slip, kinematics.
//!
//! Per tick `k`, with command `u_c` (already clipped by the controller):
//! 1. `u_c = clip(u_c, +-max_wheel_speed)`;
//!    delay of `d` whole ticks (`robot.delay_ticks`, 0 without): the motor's input at tick `k`
//!    is the command of tick `k - d`, and 0 for `k < d` (the robot at rest);
//! 2. motor lag `u <- alpha u + (1 - alpha) u_c`, `alpha = exp(-dt / tau)` (`alpha = 0` when
//!    `tau < 1e-3`); `u` is the motor output the encoders see;
//!    or, with a damping ratio `zeta` (`robot.motor_damping`), a second-order motor per wheel,
//!    `u'' = w^2 (u_c - u) - 2 zeta w u'` with `w = 1 / tau`, discretized exactly for the command
//!    held over the tick: `[u, u'] <- Ad [u, u'] + Bd u_c` ([`Motor2`]; the output follows the
//!    command when `tau < 1e-3`, as for the lag); the rate `u'` lives in [`RobotState`];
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
    /// The second-order motor (`robot.motor_damping`); `None`: the first-order lag.
    motor2: Option<Motor2<T>>,
}

/// A second-order motor per wheel, `u'' = w^2 (c - u) - 2 zeta w u'`, discretized exactly for
/// the command `c` held over the tick (zero-order hold): `[u, u']_{k+1} = ad [u, u']_k + bd
/// c_k`, with `[[ad, bd], [0, 1]] = exp(M dt)` of the augmented matrix `M = [[0, 1, 0], [-w^2,
/// -2 zeta w, w^2], [0, 0, 0]]`. Unit gain: a held command is reached with no error.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motor2<T = f64> {
    pub ad: [[T; 2]; 2],
    pub bd: [T; 2],
}

type Mat3<T> = [[T; 3]; 3];

fn mat3_mul<T: Real>(a: &Mat3<T>, b: &Mat3<T>) -> Mat3<T> {
    std::array::from_fn(|i| {
        std::array::from_fn(|j| a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j])
    })
}

/// `exp(m)` of a 3x3 matrix over any scalar: scaling and squaring of a Taylor series (only
/// `+`, `*` and division by `f64`, so that it carries dual numbers). Scaled until the largest
/// absolute row sum (of the values) is at most 1/2, the series to the 18th power (a remainder
/// below 1e-22 relative), then squared back.
pub fn expm3<T: Real>(m: &Mat3<T>) -> Mat3<T> {
    let norm = m
        .iter()
        .map(|row| row.iter().map(|v| v.re().abs()).sum::<f64>())
        .fold(0.0, f64::max);
    let mut squarings = 0;
    let mut scale = 1.0;
    while norm * scale > 0.5 && squarings < 64 {
        scale *= 0.5;
        squarings += 1;
    }
    let a: Mat3<T> = m.map(|row| row.map(|v| v * scale));
    let eye: Mat3<T> =
        std::array::from_fn(|i| std::array::from_fn(|j| T::cst(if i == j { 1.0 } else { 0.0 })));
    let mut out = eye;
    let mut term = eye;
    for i in 1..=18 {
        term = mat3_mul(&term, &a).map(|row| row.map(|v| v / i as f64));
        for r in 0..3 {
            for c in 0..3 {
                out[r][c] += term[r][c];
            }
        }
    }
    for _ in 0..squarings {
        out = mat3_mul(&out, &out);
    }
    out
}

impl<T: Real> Motor2<T> {
    /// The motor of natural frequency `1 / tau` rad/s and damping ratio `zeta`, over a tick of
    /// `dt` (`tau > 0`).
    pub fn new(dt: f64, tau: T, zeta: T) -> Self {
        let w = tau.recip();
        let w2 = w * w;
        let z = T::cst(0.0);
        let m = [
            [z, T::cst(dt), z],
            [-(w2 * dt), -(zeta * w * (2.0 * dt)), w2 * dt],
            [z, z, z],
        ];
        let e = expm3(&m);
        Self {
            ad: [[e[0][0], e[0][1]], [e[1][0], e[1][1]]],
            bd: [e[0][2], e[1][2]],
        }
    }

    /// One tick of one wheel: its output `u` and rate `du` under the command `c`.
    #[inline(always)]
    pub fn step(&self, u: T, du: T, c: T) -> (T, T) {
        let (a, b) = (&self.ad, &self.bd);
        (
            a[0][0] * u + a[0][1] * du + b[0] * c,
            a[1][0] * u + a[1][1] * du + b[1] * c,
        )
    }
}

/// The robot's state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RobotState<T = f64> {
    pub pose: Pose<T>,
    /// Motor output, before slip.
    pub wheels: Wheels<T>,
    /// The commands in flight (with an actuation delay; untouched without one).
    pub in_flight: InFlight<T>,
    /// The motors' rates `u'` (rad/s^2) of a second-order motor; zero and untouched for the
    /// first-order lag.
    pub motor_rate: Wheels<T>,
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
            motor2: None,
        }
    }

    /// This robot with a second-order motor of damping ratio `zeta` and natural frequency `1 /
    /// tau` rad/s (`tau` the time constant it was built with), or the first-order lag for
    /// `None`. Below [`MIN_TIME_CONSTANT`] the motor stays without lag (the output follows the
    /// command).
    pub fn with_motor_damping(self, tau: T, zeta: Option<T>) -> Self {
        let motor2 = zeta
            .filter(|_| tau.re() >= MIN_TIME_CONSTANT)
            .map(|z| Motor2::new(self.dt, tau, z));
        Self { motor2, ..self }
    }

    /// The second-order motor, if it has one.
    pub fn motor2(&self) -> Option<&Motor2<T>> {
        self.motor2.as_ref()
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
        .with_motor_damping(
            params.time_constant,
            cfg.robot.motor_damping.map(|_| params.motor_damping),
        )
    }

    /// One tick of the model without saturation and slip (slip's mean is none): motor lag
    /// (always the first-order one: a controller's model of the motor), then kinematics. The
    /// prediction of a controller that assumes these parameters (MPC); with a dual-number
    /// state (the parameters constants), its per-tick Jacobians.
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
        match &self.motor2 {
            None => s.wheels = motor_lag(s.wheels, cmd, self.alpha, self.beta),
            Some(m) => {
                let (ur, dr) = m.step(s.wheels.r, s.motor_rate.r, cmd.r);
                let (ul, dl) = m.step(s.wheels.l, s.motor_rate.l, cmd.l);
                s.wheels = Wheels::new(ur, ul);
                s.motor_rate = Wheels::new(dr, dl);
            }
        }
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
    fn the_second_order_motor_is_the_exact_step_response() {
        // Underdamped, critically damped (nearly) and overdamped: the closed-form step
        // response u(t) of u'' = w^2 (c - u) - 2 zeta w u' from rest, at the ticks.
        let (tau, dt, c) = (0.05, 0.001, 10.0);
        let w = 1.0 / tau;
        for zeta in [0.3, 0.999, 2.0] {
            let rb = robot(tau, 0.0).with_motor_damping(tau, Some(zeta));
            assert!(rb.motor2().is_some());
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
            let mut s = RobotState::default();
            for k in 1..=300 {
                rb.step(&mut s, Wheels::new(c, -c), &mut rng);
                let t = k as f64 * dt;
                let exact = if zeta < 1.0 {
                    let wd = w * (1.0 - zeta * zeta).sqrt();
                    c * (1.0
                        - (-zeta * w * t).exp() * ((wd * t).cos() + zeta * w / wd * (wd * t).sin()))
                } else {
                    let q = (zeta * zeta - 1.0).sqrt();
                    let (p1, p2) = (-w * (zeta - q), -w * (zeta + q));
                    c * (1.0 + (p2 * (p1 * t).exp() - p1 * (p2 * t).exp()) / (p1 - p2))
                };
                assert!((s.wheels.r - exact).abs() < 1e-9, "zeta {zeta} k {k}");
                assert_eq!(s.wheels.l, -s.wheels.r);
            }
            // Unit gain: the held command is reached.
            for _ in 0..20_000 {
                rb.step(&mut s, Wheels::new(c, -c), &mut rng);
            }
            assert!((s.wheels.r - c).abs() < 1e-9 && s.motor_rate.r.abs() < 1e-6);
        }
        // Without a damping, or below the lag cut-off, no second-order motor: the rate is
        // untouched, and without lag the output is the command.
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(1);
        let first = robot(tau, 0.0).with_motor_damping(tau, None);
        let mut s = RobotState::default();
        first.step(&mut s, Wheels::new(c, c), &mut rng);
        assert_eq!(s.motor_rate, Wheels::ZERO);
        let none = robot(0.0005, 0.0).with_motor_damping(0.0005, Some(0.3));
        assert!(none.motor2().is_none());
        let mut s = RobotState::default();
        none.step(&mut s, Wheels::new(c, c), &mut rng);
        assert_eq!((s.wheels, s.motor_rate), (Wheels::new(c, c), Wheels::ZERO));
    }

    #[test]
    fn expm3_is_the_exponential() {
        // A diagonal matrix and a rotation generator.
        let e = expm3(&[[1.0, 0.0, 0.0], [0.0, -2.0, 0.0], [0.0, 0.0, 30.0]]);
        for (i, v) in [1f64, -2.0, 30.0].iter().enumerate() {
            assert!(
                (e[i][i] - v.exp()).abs() < 1e-13 * v.exp(),
                "{i}: {}",
                e[i][i]
            );
        }
        let th = 7.0f64;
        let e = expm3(&[[0.0, -th, 0.0], [th, 0.0, 0.0], [0.0, 0.0, 0.0]]);
        assert!((e[0][0] - th.cos()).abs() < 1e-12 && (e[1][0] - th.sin()).abs() < 1e-12);
        assert_eq!(e[2][2], 1.0);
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

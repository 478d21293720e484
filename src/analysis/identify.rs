//! System identification of the true robot from experiment logs: maximum likelihood with
//! exact derivatives, and the Fisher information of an experiment.
//!
//! **Data.** Only what a real robot records: the wheel commands `c_k` (as sent, clipped), the
//! encoder speeds `u_hat_k` of every tick, the pose measurements `z_k` of the ticks that have
//! one (a tick without is all three `NaN`: a pose sensor slower than the control loop, or a
//! dropped frame), and `dt`. True-state columns are never read.
//!
//! **Model** (the simulator's own equations, [`crate::model::robot`]): the motor outputs follow the
//! lag `w_k = alpha w_{k-1} + (1 - alpha) clip(c_{k-d})` from `w_{-1} = 0` (`d` the actuation
//! delay in ticks, `c_j = 0` for `j < 0`) (deterministic given the commands and `tau`), or with
//! a damping ratio `zeta` (fitted, [`IdParam::MotorDamping`], or the problem's
//! `robot.motor_damping`) the simulator's second-order motor ([`crate::model::robot::Motor2`],
//! natural frequency `1 / tau`); the encoders read `u_hat_k = w_{k-1} + N(0, sigma_e^2)`,
//! `sigma_e = enc_angle_noise / dt`; the pose measured at tick `k` is the pose after tick
//! `k - 1`, `z_k = P_{k-1} + N(0, R)`, and `P_k = f(P_{k-1}, w_k (1 - eps_k))` with the
//! diff-drive kinematics of wheel radius `r` and base `L`, `eps ~ U[-s, s]` per wheel.
//!
//! **Likelihood.** The encoder part is exactly Gaussian. The pose part is evaluated through an
//! extended Kalman filter over `P` whose process noise is the slip's own covariance (`var eps =
//! s^2 / 3`, mapped through the kinematics: `Q_k = G_k diag(w_r^2 s_r^2, w_l^2 s_l^2) G_k^T / 3`),
//! so the negative log-likelihood is `sum_k 1/2 (ln det S_k + y_k^T S_k^-1 y_k)` over the
//! innovations `y_k`, `S_k` (prediction-error decomposition) of the measured ticks; a tick
//! without a measurement is predicted only (no update, no term, not counted). The filter starts
//! at the first measured tick `z_j` with covariance `R` (the encoder part and the motor lag run
//! from tick 0). Slip and sensor noise are in the model, so the information is that of the
//! stochastic experiment, not of a noise-free one. The encoder part is `sum_k ln sigma_e +
//! (u_hat - w)^2 / (2 sigma_e^2)`.
//!
//! **Sensor noise** (`sensors.enc_angle_noise`, `sensors.noise_pos`, `sensors.noise_angle`)
//! can be fitted too: the innovations' covariance `S_k = P_k^- + R` and the encoder residuals
//! carry it (the filter's one-step prediction `P^-` grows with the wheel speeds through the
//! slip, `R` does not, which is what tells slip and pose noise apart). Not fitted, the noise is
//! the known value given in [`Sensors`] (a problem's estimator section: its data sheet).
//!
//! **Estimation.** Levenberg-Marquardt on Fisher scoring: the gradient and the Fisher
//! information `I_ij = sum_k [dy_i^T S^-1 dy_j + 1/2 tr(S^-1 dS_i S^-1 dS_j)] + sum (dw_i dw_j) /
//! sigma_e^2` come exactly from one pass over [`Dual`] numbers. Start: least squares of the
//! encoder lag (for `tau`) and of windowed displacements and turns (for `r`, `r/L`), so a
//! nominal model off by a factor of five does not matter. Standard deviations are
//! `sqrt(diag I^-1)` at the estimate (the Cramer-Rao bound of the model).

// Index loops over the 5x5 information read as the formulas do.
#![allow(clippy::needless_range_loop)]

use std::sync::atomic::{AtomicBool, Ordering};

use nalgebra::{DMatrix, DVector, Matrix3, SymmetricEigen};

use crate::error::ConfigError;
use crate::limits::{MAX_DELAY_TICKS, MAX_EXPERIMENT_TICKS, MAX_IDENTIFY_TICKS};
use crate::math::{Pose, Wheels};
use crate::model::estimator::Sym3;
use crate::model::params::{lookup, names, Field, FIELDS};
use crate::model::robot::{kinematics, lag_alpha, motor_lag, Motor2, MIN_TIME_CONSTANT};
use crate::real::{Dual, Real};

/// The parameters of the true robot and its sensors that can be identified.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum IdParam {
    WheelRadius,
    BaseDiameter,
    TimeConstant,
    /// One slip half-width for both wheels.
    Slip,
    SlipR,
    SlipL,
    /// The sensors' true noise (standard deviations): encoder angle per tick, pose position
    /// and heading measurement.
    EncNoise,
    PosNoise,
    AngleNoise,
    /// The actuation delay in whole ticks (an integer: identified by profiling the
    /// likelihood over `0..=FitOptions::max_delay`, the others fitted for each candidate).
    DelayTicks,
    /// The damping ratio of a second-order motor (`robot.motor_damping`): fitted, the
    /// likelihood's motor is second order with natural frequency `1 / time_constant`.
    MotorDamping,
}

impl IdParam {
    pub const ALL: [IdParam; 11] = [
        IdParam::WheelRadius,
        IdParam::BaseDiameter,
        IdParam::TimeConstant,
        IdParam::Slip,
        IdParam::SlipR,
        IdParam::SlipL,
        IdParam::EncNoise,
        IdParam::PosNoise,
        IdParam::AngleNoise,
        IdParam::DelayTicks,
        IdParam::MotorDamping,
    ];
    /// Their entries in the parameter registry ([`FIELDS`]).
    const FIELD: [usize; 11] = [7, 8, 9, 20, 10, 11, 21, 22, 23, 24, 19];
    pub const NAMES: [&'static str; 11] = names(Self::FIELD);
    /// The default set: radius, base, time constant, one slip.
    pub const DEFAULT: [IdParam; 4] = [
        IdParam::WheelRadius,
        IdParam::BaseDiameter,
        IdParam::TimeConstant,
        IdParam::Slip,
    ];
    /// The sensors' three noise levels.
    pub const NOISE: [IdParam; 3] = [IdParam::EncNoise, IdParam::PosNoise, IdParam::AngleNoise];

    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }

    /// The parameter of this name, or of its name without the section (`wheel_radius`,
    /// `noise_pos`); an error naming it and the known names otherwise.
    pub fn parse(name: &str) -> Result<Self, ConfigError> {
        let i = lookup("params", name, &Self::FIELD, true)?;
        Ok(Self::ALL[Self::FIELD
            .iter()
            .position(|&f| f == i)
            .expect("an IdParam field")])
    }

    /// Its entry in the parameter registry: where it is written, its schema range.
    pub const fn field(self) -> &'static Field {
        &FIELDS[Self::FIELD[self as usize]]
    }

    /// The values the problem schema accepts for it (its registry entry's range).
    pub const fn schema_range(self) -> (f64, f64) {
        self.field().range
    }

    /// The relative standard deviation above which the data is said to carry almost no
    /// information about it: 10 % for the geometry and the motor, 50 % for a slip half-width (a
    /// noise level, always known less well than the quantities it blurs).
    pub fn warn_above(self) -> f64 {
        match self {
            IdParam::WheelRadius
            | IdParam::BaseDiameter
            | IdParam::TimeConstant
            | IdParam::MotorDamping => 0.1,
            _ => 0.5,
        }
    }

    /// Whether it is a whole number (the delay): profiled, not a likelihood coordinate.
    pub const fn is_integer(self) -> bool {
        self.field().integer
    }

    /// Its column in the likelihood's coordinates `[r, L, tau, s_r, s_l, sigma_enc,
    /// sigma_pos, sigma_angle, zeta]` ([`COORDS`]); none for the delay (an integer).
    pub(crate) fn columns(self) -> &'static [usize] {
        match self {
            IdParam::WheelRadius => &[0],
            IdParam::BaseDiameter => &[1],
            IdParam::TimeConstant => &[2],
            IdParam::Slip => &[3, 4],
            IdParam::SlipR => &[3],
            IdParam::SlipL => &[4],
            IdParam::EncNoise => &[5],
            IdParam::PosNoise => &[6],
            IdParam::AngleNoise => &[7],
            IdParam::DelayTicks => &[],
            IdParam::MotorDamping => &[8],
        }
    }
}

/// The true robot's model: `[wheel_radius, base_diameter, time_constant, slip_r, slip_l]`.
pub type Model = [f64; 5];

/// What is known: the time step, the wheel-speed limit, the actuation delay, the motor's
/// order (and damping) and the sensor noise (the delay, damping and noise unless fitted).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensors {
    pub dt: f64,
    pub max_wheel_speed: f64,
    /// The actuation delay in ticks (`robot.delay_ticks`): the command of tick `k` reaches
    /// the motor at tick `k + delay_ticks`.
    pub delay_ticks: usize,
    /// The damping ratio of a second-order motor (`robot.motor_damping`), `None` for the
    /// first-order lag. A fit of [`IdParam::MotorDamping`] makes it second order (and reports
    /// the fitted value here).
    pub motor_damping: Option<f64>,
    /// Encoder angle noise (rad, per tick).
    pub enc_angle_noise: f64,
    pub noise_pos: f64,
    pub noise_angle: f64,
}

impl Sensors {
    /// The time step, wheel limit and sensor noise of a problem (the noise its estimator
    /// assumes: its data sheet, not a `sensors:` section's truth).
    pub fn of(p: &crate::problem::Problem) -> Self {
        let c = p.config();
        Self {
            dt: c.time_step,
            max_wheel_speed: c.robot.max_wheel_speed,
            delay_ticks: c.robot.delay_ticks as usize,
            motor_damping: c.robot.motor_damping,
            enc_angle_noise: c.estimator.enc_angle_noise,
            noise_pos: c.estimator.noise_pos,
            noise_angle: c.estimator.noise_angle,
        }
    }

    /// The noise as likelihood coordinates `[sigma_enc, sigma_pos, sigma_angle]`.
    fn noise(&self) -> [f64; 3] {
        [self.enc_angle_noise, self.noise_pos, self.noise_angle]
    }

    /// These sensors with another noise.
    pub fn with_noise(&self, [enc, pos, angle]: [f64; 3]) -> Self {
        Self {
            enc_angle_noise: enc,
            noise_pos: pos,
            noise_angle: angle,
            ..*self
        }
    }

    /// A problem's true sensors (its `sensors:` section where it has one).
    pub fn true_of(p: &crate::problem::Problem) -> Self {
        let c = p.config();
        let t = c.sensors.unwrap_or_default();
        let s = Self::of(p);
        s.with_noise([
            t.enc_angle_noise.unwrap_or(s.enc_angle_noise),
            t.noise_pos.unwrap_or(s.noise_pos),
            t.noise_angle.unwrap_or(s.noise_angle),
        ])
    }
}

/// Number of likelihood coordinates: the five of [`Model`], the three noise levels, then the
/// motor's damping ratio (no weight for a first-order motor).
pub const COORDS: usize = 9;

/// Likelihood coordinates as a model and sensors (`s` gives the rest of the sensors; the
/// damping is taken where `s` has a second-order motor).
fn split(c: &[f64; COORDS], s: &Sensors) -> (Model, Sensors) {
    (
        [c[0], c[1], c[2], c[3], c[4]],
        Sensors {
            motor_damping: s.motor_damping.map(|_| c[8]),
            ..s.with_noise([c[5], c[6], c[7]])
        },
    )
}

/// The damping coordinate of a first-order motor: a placeholder no likelihood reads.
const NO_DAMPING: f64 = 1.0;

/// A model and sensors as likelihood coordinates.
pub(crate) fn coords(model: &Model, sensors: &Sensors) -> [f64; COORDS] {
    let n = sensors.noise();
    [
        model[0],
        model[1],
        model[2],
        model[3],
        model[4],
        n[0],
        n[1],
        n[2],
        sensors.motor_damping.unwrap_or(NO_DAMPING),
    ]
}

/// A problem's true robot as a [`Model`].
pub fn robot_model(p: &crate::problem::Problem) -> Model {
    let r = &p.config().robot;
    [
        r.wheel_radius,
        r.base_diameter,
        r.time_constant,
        r.slip_r,
        r.slip_l,
    ]
}

/// Standard deviations below these are floored (a noise-free sensor would make the
/// likelihood singular).
const MIN_POS_STD: f64 = 1e-6;
const MIN_ANGLE_STD: f64 = 1e-6;
pub(crate) const MIN_ENC_SPEED_STD: f64 = 1e-6;

/// One experiment: what the robot recorded at every tick.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Experiment {
    pub cmd: Vec<Wheels>,
    pub enc: Vec<Wheels>,
    pub meas: Vec<Pose>,
}

impl Experiment {
    /// From a simulator log (its command, encoder and measurement columns only).
    pub fn from_log(log: &[crate::sim::TickRecord]) -> Self {
        Self {
            cmd: log.iter().map(|r| r.cmd).collect(),
            enc: log.iter().map(|r| r.u_hat).collect(),
            meas: log.iter().map(|r| r.meas).collect(),
        }
    }

    /// The command that reaches the motor at tick `k` with a delay of `d` ticks: the one of
    /// tick `k - d`, 0 before the first arrives.
    #[inline]
    pub fn applied(&self, k: usize, d: usize) -> Wheels {
        if k >= d {
            self.cmd[k - d]
        } else {
            Wheels::ZERO
        }
    }

    /// Equal lengths, at least 3 ticks, commands and encoders finite on every tick, and a
    /// pose measurement either finite or missing as a whole (all three NaN: a predict-only
    /// tick) with at least [`MIN_MEASURED_TICKS`] ticks measured. An error names the row (the
    /// tick) and the column otherwise.
    pub fn check(&self, name: &str) -> Result<(), ConfigError> {
        let n = self.cmd.len();
        if n > MAX_EXPERIMENT_TICKS {
            return Err(ConfigError::new(
                name,
                format!("{n} ticks is more than an experiment may have ({MAX_EXPERIMENT_TICKS})"),
            ));
        }
        if n < 3 || self.enc.len() != n || self.meas.len() != n {
            return Err(ConfigError::new(
                name,
                format!(
                    "needs at least 3 ticks of equal length, got {} commands, {} encoder rows, {} measurements",
                    n,
                    self.enc.len(),
                    self.meas.len()
                ),
            ));
        }
        for k in 0..n {
            let (c, e, z) = (self.cmd[k], self.enc[k], self.meas[k]);
            let values = [c.r, c.l, e.r, e.l, z.x, z.y, z.theta];
            // A missing measurement is all three of it NaN; everything else must be finite.
            let checked = if is_missing(&z) {
                &values[..4]
            } else {
                &values[..]
            };
            if let Some(i) = checked.iter().position(|v| !v.is_finite()) {
                let why = if i < 4 {
                    "commands and encoders must be finite on every tick"
                } else {
                    "a tick without a pose measurement has all three of meas_x, meas_y, meas_theta NaN"
                };
                return Err(ConfigError::new(
                    name,
                    format!("row {k}: {} is {} ({why})", COLUMNS[i], values[i]),
                ));
            }
        }
        let measured = self.meas.iter().filter(|z| is_measured(z)).count();
        if measured < MIN_MEASURED_TICKS {
            return Err(ConfigError::new(
                name,
                format!(
                    "{} of its {n} ticks have a pose measurement (meas_x, meas_y, meas_theta not NaN); identification needs at least {MIN_MEASURED_TICKS}",
                    if measured == 0 {
                        "none".to_string()
                    } else {
                        format!("only {measured}")
                    }
                ),
            ));
        }
        Ok(())
    }
}

/// The fewest ticks with a pose measurement an experiment may have: the first starts the
/// filter, each later one is an innovation.
pub const MIN_MEASURED_TICKS: usize = 3;

/// An experiment's columns as a log names them (for errors).
const COLUMNS: [&str; 7] = [
    "ur_cmd",
    "ul_cmd",
    "ur_hat",
    "ul_hat",
    "meas_x",
    "meas_y",
    "meas_theta",
];

/// Whether a tick has a pose measurement (all three finite).
fn is_measured(z: &Pose) -> bool {
    z.x.is_finite() && z.y.is_finite() && z.theta.is_finite()
}

/// Whether a tick's pose measurement is missing (all three NaN): a predict-only tick.
fn is_missing(z: &Pose) -> bool {
    z.x.is_nan() && z.y.is_nan() && z.theta.is_nan()
}

/// The per-tick signals of a fit, for plots.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trace {
    /// The filter's one-step prediction of each tick's measured pose (`NaN` up to and at the
    /// first measured tick, where the filter starts; on a tick without a measurement too: the
    /// filter carries it on to the next).
    pub predicted: Vec<Pose>,
    /// Innovations `z - prediction` (angle wrapped; `NaN` on a tick without a measurement).
    pub innovation: Vec<[f64; 3]>,
    /// Their standard deviations `sqrt(diag S)` (`NaN` where the innovation is).
    pub innovation_std: Vec<[f64; 3]>,
    /// The model's motor outputs, compared with the encoders one tick later.
    pub motor: Vec<Wheels>,
    /// The normalized innovation squared `y^T S^-1 y` of each measured tick (`NaN` where the
    /// innovation is).
    pub nis: Vec<f64>,
    /// The filter's pose after each tick's measurement (its prediction on a tick without
    /// one; `NaN` before the filter starts): where a k-step prediction starts.
    pub filtered: Vec<Pose>,
}

/// Negative log-likelihood, its gradient and the Fisher information, in the [`COORDS`]
/// likelihood coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    pub nll: f64,
    pub grad: [f64; COORDS],
    pub fim: [[f64; COORDS]; COORDS],
    /// `sum_k g_k g_k^T` of the per-tick scores `g_k` (the "meat" of the robust sandwich
    /// covariance `I^-1 J I^-1`, which stays right where the Gaussian model of the uniform
    /// slip is not).
    pub scores: [[f64; COORDS]; COORDS],
    /// Scalar measurements used (for per-measurement losses).
    pub count: usize,
}

type D5 = Dual<COORDS>;

/// `v`, or the constant `min` below it.
fn floor(v: D5, min: f64) -> D5 {
    if v.re < min {
        D5::cst(min)
    } else {
        v
    }
}

/// One experiment's likelihood over dual numbers seeded in all [`COORDS`] coordinates.
fn evaluate_one(
    exp: &Experiment,
    sensors: &Sensors,
    model: &Model,
    mut trace: Option<&mut Trace>,
    cancel: &AtomicBool,
) -> Evaluation {
    let c = coords(model, sensors);
    let th: [D5; COORDS] = std::array::from_fn(|i| D5::var(c[i], i));
    let [r, l, tau, s_r, s_l, n_enc, n_pos, n_ang, zeta] = th;
    let dt = sensors.dt;
    let alpha = lag_alpha(dt, tau);
    let beta = alpha.sub_from(1.0);
    // The second-order motor where the sensors say so (the damping fitted or known), the
    // simulator's own discretization; below the time constant cut-off no lag either way.
    let motor2 = sensors
        .motor_damping
        .filter(|_| tau.re() >= MIN_TIME_CONSTANT)
        .map(|_| Motor2::new(dt, tau, zeta));
    let mut rate = Wheels::new(D5::cst(0.0), D5::cst(0.0));
    let r_over_l = r / l;
    let var_r = s_r * s_r / 3.0;
    let var_l = s_l * s_l / 3.0;
    let sig_e = floor(n_enc / dt, MIN_ENC_SPEED_STD);
    let ln_sig_e = sig_e.ln();
    let d_sig_e = sig_e.eps.map(|v| v / sig_e.re);
    let np = floor(n_pos, MIN_POS_STD);
    let na = floor(n_ang, MIN_ANGLE_STD);
    let (rp, ra) = (np * np, na * na);
    let rdiag = [rp, rp, ra];
    let zero = D5::cst(0.0);

    let mut nll = D5::cst(0.0);
    let mut fim = [[0.0; COORDS]; COORDS];
    let mut scores = [[0.0; COORDS]; COORDS];
    let mut before = nll;
    let mut add_score = |nll: D5, before: &mut D5| {
        let g = (nll - *before).eps;
        for i in 0..COORDS {
            for j in 0..COORDS {
                scores[i][j] += g[i] * g[j];
            }
        }
        *before = nll;
    };
    let mut count = 0;
    let n = exp.cmd.len();
    // Motor output after the previous tick (w_{-1} = 0): the motors and encoders run from
    // tick 0 whatever is measured.
    let mut w = Wheels::new(D5::cst(0.0), D5::cst(0.0));
    // The pose filter starts at the first measured tick, from its measurement with covariance
    // R (ticks before it have no pose to predict from).
    let start = exp.meas.iter().position(is_measured).unwrap_or(n);
    let nan = f64::NAN;
    let mut x = Pose::<D5>::lift(
        exp.meas
            .get(start)
            .copied()
            .unwrap_or(Pose::new(nan, nan, nan)),
    );
    let mut p = Sym3([rp, zero, zero, rp, zero, ra]);
    // No innovation at a tick: before the filter starts (tick 0 included), or no measurement.
    let no_innovation = |t: &mut Trace, pred: Pose, filtered: Pose| {
        t.predicted.push(pred);
        t.innovation.push([nan; 3]);
        t.innovation_std.push([nan; 3]);
        t.nis.push(nan);
        t.filtered.push(filtered);
    };
    let unknown = Pose::new(nan, nan, nan);
    if let Some(t) = trace.as_deref_mut() {
        no_innovation(t, unknown, if start == 0 { x.re() } else { unknown });
    }
    for k in 0..n {
        if k % CANCEL_TICKS == 0 && k > 0 && cancel.load(Ordering::Relaxed) {
            // Interrupted: the caller sees the flag and discards this evaluation.
            break;
        }
        if k > 0 {
            add_score(nll, &mut before);
        }
        // Encoders at tick k read w_{k-1}: N(w, sigma_e^2), whose information is
        // dw dw^T / sigma_e^2 + 2 dsigma dsigma^T / sigma_e^2.
        for (e, m) in [(exp.enc[k].r, w.r), (exp.enc[k].l, w.l)] {
            let res = (m - e) / sig_e;
            nll += ln_sig_e + res * res * 0.5;
            let dm = m.eps.map(|v| v / sig_e.re);
            for i in 0..COORDS {
                for j in 0..COORDS {
                    fim[i][j] += dm[i] * dm[j] + 2.0 * d_sig_e[i] * d_sig_e[j];
                }
            }
            count += 1;
        }
        // Motor output of tick k, then the move to the pose measured at tick k + 1.
        let c = Wheels::lift(
            exp.applied(k, sensors.delay_ticks)
                .clip(sensors.max_wheel_speed),
        );
        match &motor2 {
            None => w = motor_lag(w, c, alpha, beta),
            Some(m) => {
                let (ur, dr) = m.step(w.r, rate.r, c.r);
                let (ul, dl) = m.step(w.l, rate.l, c.l);
                w = Wheels::new(ur, ul);
                rate = Wheels::new(dr, dl);
            }
        }
        if let Some(t) = trace.as_deref_mut() {
            t.motor.push(w.re());
        }
        if k + 1 == n {
            break;
        }
        if k < start {
            if let Some(t) = trace.as_deref_mut() {
                no_innovation(t, unknown, if k + 1 == start { x.re() } else { unknown });
            }
            continue;
        }
        let (sin, cos) = x.theta.sin_cos();
        let body = kinematics(&mut x, w, r, r_over_l, dt);
        // Slip noise mapped through the kinematics: G = d(x, y, th) / d(eps_r, eps_l).
        let gv = r * (-0.5 * dt);
        let g = [
            [gv * w.r * cos, gv * w.l * cos],
            [gv * w.r * sin, gv * w.l * sin],
            [r_over_l * w.r * (-dt), r_over_l * w.l * dt],
        ];
        let q = |a: usize, b: usize| g[a][0] * g[b][0] * var_r + g[a][1] * g[b][1] * var_l;
        let qm = Sym3([q(0, 0), q(0, 1), q(0, 2), q(1, 1), q(1, 2), q(2, 2)]);
        p = p
            .propagate(-(body.v * sin * dt), body.v * cos * dt)
            .plus(qm);
        let z = exp.meas[k + 1];
        if !is_measured(&z) {
            // A predict-only tick: the filter carries the prediction to the next tick, no
            // likelihood term, nothing counted.
            if let Some(t) = trace.as_deref_mut() {
                no_innovation(t, x.re(), x.re());
            }
            continue;
        }
        let u = p.measurement_update(rdiag, x, Pose::lift(z));
        let (y, adj) = (u.y, u.adj);
        // y^T S^-1 y = y^T adj y / det.
        let mut quad = D5::cst(0.0);
        for a in 0..3 {
            let row = adj.row(a);
            quad += y[a] * (row[0] * y[0] + row[1] * y[1] + row[2] * y[2]);
        }
        nll += (u.det.ln() + quad * u.det.recip()) * 0.5;
        count += 3;
        let s = u.s;
        // Fisher information of this innovation.
        let sre = s.re().to_matrix();
        let sinv = sre.try_inverse().unwrap_or_else(Matrix3::zeros);
        let dy: [nalgebra::Vector3<f64>; COORDS] =
            std::array::from_fn(|i| nalgebra::Vector3::new(y[0].eps[i], y[1].eps[i], y[2].eps[i]));
        let ds: [Matrix3<f64>; COORDS] = std::array::from_fn(|i| {
            let e = s.0.map(|v| v.eps[i]);
            sinv * Sym3(e).to_matrix()
        });
        for i in 0..COORDS {
            let sy = sinv * dy[i];
            for j in i..COORDS {
                let v = dy[j].dot(&sy) + 0.5 * (ds[i] * ds[j]).trace();
                fim[i][j] += v;
                if i != j {
                    fim[j][i] += v;
                }
            }
        }
        if let Some(t) = trace.as_deref_mut() {
            t.predicted.push(x.re());
            t.innovation.push(y.map(|v| v.re));
            t.innovation_std
                .push([sre[(0, 0)].sqrt(), sre[(1, 1)].sqrt(), sre[(2, 2)].sqrt()]);
            t.nis.push(quad.re / u.det.re);
            t.filtered.push(u.pose.re());
        }
        x = u.pose;
        p = u.p;
    }
    add_score(nll, &mut before);
    Evaluation {
        nll: nll.re,
        grad: nll.eps,
        fim,
        scores,
        count,
    }
}

/// Ticks of an experiment between two looks at a cancel flag.
const CANCEL_TICKS: usize = 4096;

/// The likelihood of several experiments (a sum), with their traces if asked for.
pub fn evaluate(
    exps: &[Experiment],
    sensors: &Sensors,
    model: &Model,
    traces: Option<&mut Vec<Trace>>,
) -> Evaluation {
    evaluate_cancellable(exps, sensors, model, traces, &AtomicBool::new(false))
}

/// [`evaluate`], stopping early (with a partial sum the caller must discard) once `cancel`
/// is set: it is looked at every 4096 ticks (`CANCEL_TICKS`).
pub fn evaluate_cancellable(
    exps: &[Experiment],
    sensors: &Sensors,
    model: &Model,
    traces: Option<&mut Vec<Trace>>,
    cancel: &AtomicBool,
) -> Evaluation {
    let mut total = Evaluation {
        nll: 0.0,
        grad: [0.0; COORDS],
        fim: [[0.0; COORDS]; COORDS],
        scores: [[0.0; COORDS]; COORDS],
        count: 0,
    };
    let mut local = Vec::new();
    let want = traces.is_some();
    for e in exps {
        let mut t = Trace::default();
        if cancel.load(Ordering::Relaxed) {
            break;
        }
        let ev = evaluate_one(e, sensors, model, want.then_some(&mut t), cancel);
        total.nll += ev.nll;
        total.count += ev.count;
        for i in 0..COORDS {
            total.grad[i] += ev.grad[i];
            for j in 0..COORDS {
                total.fim[i][j] += ev.fim[i][j];
                total.scores[i][j] += ev.scores[i][j];
            }
        }
        if want {
            local.push(t);
        }
    }
    if let Some(t) = traces {
        *t = local;
    }
    total
}

/// Options of a fit.
#[derive(Debug, Clone, PartialEq)]
pub struct FitOptions {
    pub params: Vec<IdParam>,
    /// The model the fit starts from where the data gives no better start (and the values of
    /// the parameters not fitted).
    pub nominal: Model,
    pub max_iterations: usize,
    /// The largest actuation delay the profile tries when `params` has
    /// [`IdParam::DelayTicks`] (at most [`MAX_DELAY_TICKS`]); unused otherwise.
    pub max_delay: usize,
}

/// The default [`FitOptions::max_delay`]: 6 ticks (60 ms at 100 Hz).
pub const DEFAULT_MAX_DELAY: usize = 6;

/// A fitted model with its uncertainty.
#[derive(Debug, Clone, PartialEq)]
pub struct Fit {
    pub params: Vec<IdParam>,
    pub model: Model,
    /// The sensors with their noise as fitted (the known values where not fitted).
    pub sensors: Sensors,
    /// The fitted parameters' values, standard deviations (Cramer-Rao, `sqrt(diag I^-1)`).
    pub values: Vec<f64>,
    pub std: Vec<f64>,
    /// Robust (sandwich) standard deviations, `sqrt(diag I^-1 J I^-1)` with `J` the sum of
    /// the per-tick score outer products: a check on the Gaussian model of the slip.
    pub robust_std: Vec<f64>,
    /// Fisher information of the fitted parameters, and its inverse (infinite or NaN where
    /// the information has no weight).
    pub fim: Vec<Vec<f64>>,
    pub covariance: Vec<Vec<f64>>,
    /// Per experiment, the signals of the fit at the estimate.
    pub traces: Vec<Trace>,
    /// Negative log-likelihood per scalar measurement (constant terms dropped).
    pub loss: f64,
    /// The negative log-likelihood itself (constant terms dropped).
    pub nll: f64,
    pub iterations: usize,
    pub converged: bool,
    /// Parameters the data does not pin down (relative standard deviation above
    /// [`IdParam::warn_above`], or a direction of the information with no weight), with why.
    pub warnings: Vec<String>,
    /// Root mean square of the normalized innovations and encoder residuals (about 1 when
    /// the model explains the data).
    pub residual_rms: f64,
    /// Parameters whose estimate is held at a bound of its schema range
    /// ([`IdParam::schema_range`]): the data asks for a value no valid robot has (also in
    /// `warnings`).
    pub at_bound: Vec<IdParam>,
    /// The actuation delay of the model, in ticks: the best of the profile when it is
    /// fitted (`params` then has [`IdParam::DelayTicks`], which has no entry in `values`,
    /// `std`, `fim`: an integer has no Fisher information), else the known one.
    pub delay_ticks: usize,
    /// When the delay is fitted: the negative log-likelihood (constant terms dropped) of the
    /// best fit of the other parameters at each candidate delay `0..=max_delay` (infinite
    /// where that fit failed); empty otherwise.
    pub delay_profile: Vec<f64>,
}

/// Parameters mapped to the five model coordinates: `A` with `theta_full = A theta_free`.
pub(crate) fn selection(params: &[IdParam]) -> DMatrix<f64> {
    let mut a = DMatrix::zeros(COORDS, params.len());
    for (j, p) in params.iter().enumerate() {
        for &c in p.columns() {
            a[(c, j)] = 1.0;
        }
    }
    a
}

pub(crate) fn reduce(ev: &Evaluation, a: &DMatrix<f64>) -> (DVector<f64>, DMatrix<f64>) {
    let g = DVector::from_row_slice(&ev.grad);
    let f = DMatrix::from_fn(COORDS, COORDS, |i, j| ev.fim[i][j]);
    (a.transpose() * g, a.transpose() * f * a)
}

/// Least-squares start from the data: `tau` from the encoder lag, `r` from windowed
/// displacements, `r / L` from windowed turns. `None` entries fall back to the nominal.
pub fn initial_guess(exps: &[Experiment], sensors: &Sensors) -> [Option<f64>; 3] {
    guess_from(exps, sensors, false)
}

/// [`initial_guess`]; with `unwrap`, a window's turn is the sum of the wrapped turns between
/// its measured ticks rather than the wrapped difference of its ends, so that a window that
/// turns past half a revolution still counts (a ringing second-order motor can turn the robot
/// that fast; used for a second-order motor, fitted or known, so that every fit of the
/// first-order model starts as before).
fn guess_from(exps: &[Experiment], sensors: &Sensors, unwrap: bool) -> [Option<f64>; 3] {
    let dt = sensors.dt;
    // enc_{k+1} - c_k = alpha (enc_k - c_k) + noise.
    let (mut sab, mut sbb) = (0.0, 0.0);
    for e in exps {
        for k in 0..e.cmd.len().saturating_sub(1) {
            let c = e
                .applied(k, sensors.delay_ticks)
                .clip(sensors.max_wheel_speed);
            for (a, b) in [
                (e.enc[k + 1].r - c.r, e.enc[k].r - c.r),
                (e.enc[k + 1].l - c.l, e.enc[k].l - c.l),
            ] {
                sab += a * b;
                sbb += b * b;
            }
        }
    }
    let alpha = if sbb > 0.0 { sab / sbb } else { f64::NAN };
    let tau = if alpha.is_finite() && alpha > 1e-6 && alpha < 1.0 - 1e-9 {
        Some(-dt / alpha.ln())
    } else if alpha.is_finite() && alpha <= 1e-6 {
        Some(LOWER_MODEL[2])
    } else {
        None
    };
    // Windows of M ticks or more between measured ticks: measured displacement along the
    // mean heading against the encoder distance per unit radius; measured turn against the
    // encoder turn per unit r / L. A window ends at the first measured tick M or more ticks
    // after its start (so M ticks exactly where every tick is measured); one longer than
    // MAX_WINDOW (a long gap in the measurements, where a turn may pass half a revolution)
    // is not used.
    const M: usize = 25;
    const MAX_WINDOW: usize = 4 * M;
    let (mut sdp, mut spp, mut sth, mut stt) = (0.0, 0.0, 0.0, 0.0);
    for e in exps {
        let n = e.cmd.len();
        let next_measured = |from: usize| (from..n).find(|&j| is_measured(&e.meas[j]));
        let Some(mut k) = next_measured(0) else {
            continue;
        };
        while let Some(end) = next_measured(k + M) {
            let start = std::mem::replace(&mut k, end);
            if end - start > MAX_WINDOW {
                continue;
            }
            let (z0, z1) = (e.meas[start], e.meas[end]);
            let (mut dist, mut turn) = (0.0, 0.0);
            // z_start -> z_end is the move of ticks start .. end-1; the encoder one tick later
            // reads the motor output of each of them.
            for j in start..end {
                let u = e.enc[j + 1];
                dist += 0.5 * (u.r + u.l) * dt;
                turn += (u.r - u.l) * dt;
            }
            let measured_turn = if unwrap {
                let mut last = z0.theta;
                let mut sum = 0.0;
                for j in start + 1..=end {
                    if is_measured(&e.meas[j]) {
                        sum += crate::math::wrap_angle(e.meas[j].theta - last);
                        last = e.meas[j].theta;
                    }
                }
                sum
            } else {
                crate::math::wrap_angle(z1.theta - z0.theta)
            };
            let heading = z0.theta + 0.5 * measured_turn;
            let d = (z1.x - z0.x) * heading.cos() + (z1.y - z0.y) * heading.sin();
            sdp += d * dist;
            spp += dist * dist;
            sth += measured_turn * turn;
            stt += turn * turn;
        }
    }
    let r = (spp > 0.0).then(|| sdp / spp).filter(|v| *v > 0.0);
    let rho = (stt > 0.0).then(|| sth / stt).filter(|v| *v > 0.0);
    let l = match (r, rho) {
        (Some(r), Some(rho)) => Some(r / rho),
        _ => None,
    };
    [r, l, tau]
}

/// Most ticks (over all experiments) [`motor2_start`] reads: enough for a start.
const MOTOR2_START_TICKS: usize = 50_000;

/// The start of a second-order motor's time constant and damping ratio: the least squares
/// of the encoder residuals `enc_{k+1} - u_k` (the simulator's [`Motor2`] driven by the
/// applied commands) over a grid of damping ratios across the schema's range (or the `known`
/// one) and, when it is fitted, of time constants from a quarter to four times `tau` (else
/// `tau` alone).
fn motor2_start(
    exps: &[Experiment],
    sensors: &Sensors,
    tau: f64,
    fit_tau: bool,
    known: Option<f64>,
) -> (f64, f64) {
    let (zlo, zhi) = IdParam::MotorDamping.schema_range();
    let zetas: Vec<f64> = match known {
        Some(z) => vec![z],
        None => (0..=16)
            .map(|i| zlo * (zhi / zlo).powf(i as f64 / 16.0))
            .collect(),
    };
    let taus: Vec<f64> = if fit_tau {
        (-8..=8)
            .map(|j| tau * 2f64.powf(j as f64 / 4.0))
            .filter(|t| *t >= LOWER_MODEL[2] && *t <= IdParam::TimeConstant.schema_range().1)
            .collect()
    } else {
        vec![tau]
    };
    let mut best = (f64::INFINITY, tau, known.unwrap_or(GENERIC_DAMPING));
    for &t in &taus {
        if t < MIN_TIME_CONSTANT {
            continue;
        }
        for &z in &zetas {
            let m = Motor2::new(sensors.dt, t, z);
            let mut ss = 0.0;
            let mut ticks = 0;
            for e in exps {
                let (mut u, mut du) = (Wheels::ZERO, Wheels::ZERO);
                for k in 0..e.cmd.len().saturating_sub(1) {
                    if ticks >= MOTOR2_START_TICKS {
                        break;
                    }
                    let c = e
                        .applied(k, sensors.delay_ticks)
                        .clip(sensors.max_wheel_speed);
                    let (ur, dr) = m.step(u.r, du.r, c.r);
                    let (ul, dl) = m.step(u.l, du.l, c.l);
                    (u, du) = (Wheels::new(ur, ul), Wheels::new(dr, dl));
                    ss += (e.enc[k + 1].r - u.r).powi(2) + (e.enc[k + 1].l - u.l).powi(2);
                    ticks += 1;
                }
            }
            if ss < best.0 {
                best = (ss, t, z);
            }
        }
    }
    (best.1, best.2)
}

/// The bounds each coordinate is kept in during the fit (a time constant below
/// [`MIN_TIME_CONSTANT`] is no lag at all, with no derivative: stay above it).
const LOWER_MODEL: Model = [
    IdParam::WheelRadius.schema_range().0,
    IdParam::BaseDiameter.schema_range().0,
    2.0 * MIN_TIME_CONSTANT,
    1e-4,
    1e-4,
];

/// The upper bound of each coordinate: its schema range's ([`IdParam::schema_range`]), so an
/// estimate is always a valid robot (held at the bound, and reported, where the data asks for
/// more).
fn upper() -> [f64; COORDS] {
    use IdParam::*;
    [
        WheelRadius,
        BaseDiameter,
        TimeConstant,
        SlipR,
        SlipL,
        EncNoise,
        PosNoise,
        AngleNoise,
        MotorDamping,
    ]
    .map(|p| p.schema_range().1)
}

/// The error of a fit stopped by its cancel flag.
pub fn interrupted() -> ConfigError {
    ConfigError::new("(interrupted)", "the fit was interrupted")
}

/// The lower bound of each coordinate; the noise levels' are the likelihood's own floors (the
/// encoder's is [`MIN_ENC_SPEED_STD`] in speed, so `MIN_ENC_SPEED_STD dt` in angle): below a
/// floor the likelihood is flat.
fn lower(dt: f64) -> [f64; COORDS] {
    let m = LOWER_MODEL;
    [
        m[0],
        m[1],
        m[2],
        m[3],
        m[4],
        MIN_ENC_SPEED_STD * dt,
        MIN_POS_STD,
        MIN_ANGLE_STD,
        IdParam::MotorDamping.schema_range().0,
    ]
}
/// Generic starts of the time constant and slip when the data gives none (never the
/// problem's own robot section, which in a simulated experiment is the hidden truth).
const GENERIC_TAU: f64 = 0.05;
const GENERIC_SLIP: f64 = 0.05;
/// The start of a fitted motor damping ratio.
const GENERIC_DAMPING: f64 = 0.7;

/// Maximum-likelihood fit of `opts.params` to the experiments.
pub fn fit(exps: &[Experiment], sensors: &Sensors, opts: &FitOptions) -> Result<Fit, ConfigError> {
    fit_cancellable(exps, sensors, opts, &AtomicBool::new(false))
}

/// [`fit`], answering `cancel` between likelihood evaluations (and every few thousand ticks
/// inside one): once it is set, the fit stops with [`interrupted`].
///
/// With [`IdParam::DelayTicks`] among the parameters, the delay is profiled: the other
/// parameters are fitted for each candidate `d` in `0..=opts.max_delay` and the fit of the
/// least negative log-likelihood is kept (the same data and measurement count for every
/// candidate, so their likelihoods compare directly).
pub fn fit_cancellable(
    exps: &[Experiment],
    sensors: &Sensors,
    opts: &FitOptions,
    cancel: &AtomicBool,
) -> Result<Fit, ConfigError> {
    check_inputs(exps, sensors, opts)?;
    if !opts.params.contains(&IdParam::DelayTicks) {
        return fit_continuous(exps, sensors, opts, cancel);
    }
    let inner = FitOptions {
        params: opts
            .params
            .iter()
            .copied()
            .filter(|p| !p.is_integer())
            .collect(),
        ..opts.clone()
    };
    let mut best: Option<(f64, Fit)> = None;
    let mut profile = Vec::with_capacity(opts.max_delay + 1);
    let mut first_err = None;
    for d in 0..=opts.max_delay {
        let s = Sensors {
            delay_ticks: d,
            ..*sensors
        };
        match fit_continuous(exps, &s, &inner, cancel) {
            Ok(f) => {
                let nll = f.nll;
                profile.push(nll);
                if best.as_ref().is_none_or(|(b, _)| nll < *b) {
                    best = Some((nll, f));
                }
            }
            Err(e) if cancel.load(Ordering::Relaxed) => return Err(e),
            Err(e) => {
                profile.push(f64::INFINITY);
                first_err.get_or_insert(e);
            }
        }
    }
    let Some((_, mut f)) = best else {
        return Err(first_err.unwrap_or_else(interrupted));
    };
    f.delay_profile = profile;
    if f.delay_ticks == opts.max_delay && opts.max_delay > 0 {
        f.warnings.push(format!(
            "robot.delay_ticks: {} ticks, the largest candidate tried (the delay may be longer: raise the largest delay tried, at most {MAX_DELAY_TICKS})",
            opts.max_delay
        ));
    }
    Ok(f)
}

/// The fit of the continuous parameters (every one of `opts.params`), the delay known.
fn fit_continuous(
    exps: &[Experiment],
    sensors: &Sensors,
    opts: &FitOptions,
    cancel: &AtomicBool,
) -> Result<Fit, ConfigError> {
    let first = fit_from(exps, sensors, opts, cancel, false)?;
    let second_order =
        sensors.motor_damping.is_some() || opts.params.contains(&IdParam::MotorDamping);
    // A window that turned past half a revolution misleads the plain start of r and L (its
    // turn wraps): then the unwrapped start is tried too and the better fit kept. Where no
    // window does, the two starts are one and the fit is the plain one.
    if second_order || guess_from(exps, sensors, false) == guess_from(exps, sensors, true) {
        return Ok(first);
    }
    match fit_from(exps, sensors, opts, cancel, true) {
        Ok(f) if f.nll < first.nll => Ok(f),
        Err(e) if cancel.load(Ordering::Relaxed) => Err(e),
        _ => Ok(first),
    }
}

/// [`fit_continuous`] from the start of [`guess_from`] with `unwrap` (always unwrapped for a
/// second-order motor).
fn fit_from(
    exps: &[Experiment],
    sensors: &Sensors,
    opts: &FitOptions,
    cancel: &AtomicBool,
    unwrap: bool,
) -> Result<Fit, ConfigError> {
    let a = selection(&opts.params);
    let lower = lower(sensors.dt);
    let upper = upper();
    // A fitted damping makes the motor second order, from a generic start (never the
    // problem's own value, which in a simulated experiment is the hidden truth).
    let damped;
    let sensors = if opts.params.contains(&IdParam::MotorDamping) {
        damped = Sensors {
            motor_damping: Some(GENERIC_DAMPING),
            ..*sensors
        };
        &damped
    } else {
        sensors
    };
    let mut model = coords(&opts.nominal, sensors);
    let guess = guess_from(exps, sensors, unwrap || sensors.motor_damping.is_some());
    for (c, g) in guess.iter().enumerate() {
        if let Some(v) = g {
            if a.row(c).iter().any(|&x| x != 0.0) && v.is_finite() {
                model[c] = *v;
            }
        }
    }
    // A fitted time constant or slip without a data-driven start starts from a generic value.
    let fitted = |c: usize| a.row(c).iter().any(|&x| x != 0.0);
    if fitted(2) && guess[2].is_none() {
        model[2] = GENERIC_TAU;
    }
    for c in [3, 4] {
        if fitted(c) {
            model[c] = GENERIC_SLIP;
        }
    }
    // A second-order motor's fitted damping and/or time constant start from the best of a
    // coarse grid of the encoder residuals: its ringing misleads the first-order lag's start.
    if sensors.motor_damping.is_some() && (fitted(2) || fitted(8)) {
        let known = (!fitted(8)).then_some(model[8]);
        (model[2], model[8]) = motor2_start(exps, sensors, model[2], fitted(2), known);
    }
    for c in 0..COORDS {
        if c < 5 || fitted(c) {
            model[c] = model[c].max(lower[c]).min(upper[c]);
        }
    }
    let eval = |m: &[f64; COORDS], traces: Option<&mut Vec<Trace>>| {
        let (model, sensors) = split(m, sensors);
        let ev = evaluate_cancellable(exps, &sensors, &model, traces, cancel);
        if cancel.load(Ordering::Relaxed) {
            Err(interrupted())
        } else {
            Ok(ev)
        }
    };
    let free = |m: &[f64; COORDS]| -> DVector<f64> {
        DVector::from_iterator(
            opts.params.len(),
            opts.params.iter().map(|p| m[p.columns()[0]]),
        )
    };
    let set = |m: &[f64; COORDS], th: &DVector<f64>| -> [f64; COORDS] {
        let mut out = *m;
        for (j, p) in opts.params.iter().enumerate() {
            for &c in p.columns() {
                out[c] = th[j].max(lower[c]).min(upper[c]);
            }
        }
        out
    };
    let mut ev = eval(&model, None)?;
    if !ev.nll.is_finite() {
        return Err(ConfigError::new(
            "logs",
            "the likelihood is not finite at the start (commands, encoders and measurements that no robot of this kind produces?)",
        ));
    }
    let mut lambda = 1e-3;
    let mut converged = false;
    let mut it = 0;
    while it < opts.max_iterations {
        it += 1;
        let (g, f) = reduce(&ev, &a);
        let th = free(&model);
        let mut accepted = false;
        for _ in 0..30 {
            let mut lhs = f.clone();
            for i in 0..lhs.nrows() {
                lhs[(i, i)] += lambda * f[(i, i)].max(1e-12);
            }
            let Some(step) = lhs.clone().cholesky().map(|c| c.solve(&(-&g))) else {
                lambda = (lambda * 10.0).max(1e-6);
                continue;
            };
            let cand = set(&model, &(&th + &step));
            let e2 = eval(&cand, None)?;
            if e2.nll.is_finite() && e2.nll <= ev.nll {
                let rel = (0..th.len())
                    .map(|j| step[j].abs() / th[j].abs().max(1e-9))
                    .fold(0.0, f64::max);
                let dn = ev.nll - e2.nll;
                model = cand;
                ev = e2;
                lambda = (lambda * 0.1).max(1e-9);
                accepted = true;
                if rel < 1e-9 || dn < 1e-10 * (1.0 + ev.nll.abs()) {
                    converged = true;
                }
                break;
            }
            lambda = (lambda * 10.0).max(1e-6);
        }
        if !accepted {
            // No step lowers the likelihood: at the optimum to round-off.
            converged = true;
        }
        if converged {
            break;
        }
    }
    let (_, f) = reduce(&ev, &a);
    let (cov, mut warnings) = covariance(&f, &free(&model), &opts.params);
    let mut at_bound = Vec::new();
    for p in &opts.params {
        let c = p.columns()[0];
        let (lo, hi) = p.schema_range();
        let held = if model[c] >= upper[c] * (1.0 - 1e-9) {
            Some(hi)
        } else if lo > 0.0 && model[c] <= lo * (1.0 + 1e-9) {
            Some(lo)
        } else {
            None
        };
        if let Some(b) = held {
            at_bound.push(*p);
            warnings.push(format!(
                "{}: held at {b}, the bound of its range [{lo}, {hi}] (the data asks for a value no valid robot has: a robot unlike the model, e.g. motors weaker than their commands, or sensors noisier than assumed: identify the noise levels too)",
                p.name()
            ));
        } else if model[c] <= lower[c] * (1.0 + 1e-9) {
            warnings.push(format!(
                "{}: at its lower bound {} (the data shows none of it)",
                p.name(),
                lower[c]
            ));
        }
    }
    let values: Vec<f64> = free(&model).iter().copied().collect();
    let std: Vec<f64> = (0..values.len())
        .map(|i| {
            let c = cov[(i, i)];
            if c.is_finite() {
                c.max(0.0).sqrt()
            } else {
                f64::INFINITY
            }
        })
        .collect();
    let j = DMatrix::from_fn(COORDS, COORDS, |r, c| ev.scores[r][c]);
    let robust_std = robust_std(&cov, &(a.transpose() * j * &a), &std);
    let mut traces = Vec::new();
    eval(&model, Some(&mut traces))?;
    let mut ss = 0.0;
    let mut cnt = 0usize;
    for t in &traces {
        for (y, s) in t.innovation.iter().zip(&t.innovation_std).skip(1) {
            // NaN: a tick without a measurement (or before the first).
            if y[0].is_nan() {
                continue;
            }
            for c in 0..3 {
                ss += (y[c] / s[c]).powi(2);
                cnt += 1;
            }
        }
    }
    let (model, fitted_sensors) = split(&model, sensors);
    Ok(Fit {
        params: opts.params.clone(),
        model,
        sensors: fitted_sensors,
        values,
        std,
        robust_std,
        covariance: (0..cov.nrows())
            .map(|i| (0..cov.ncols()).map(|j| cov[(i, j)]).collect())
            .collect(),
        traces,
        fim: (0..f.nrows())
            .map(|i| (0..f.ncols()).map(|j| f[(i, j)]).collect())
            .collect(),
        loss: ev.nll / ev.count.max(1) as f64,
        iterations: it,
        converged,
        warnings,
        residual_rms: (ss / cnt.max(1) as f64).sqrt(),
        at_bound,
        delay_ticks: sensors.delay_ticks,
        delay_profile: Vec::new(),
        nll: ev.nll,
    })
}

/// Robust (sandwich) standard deviations `sqrt(diag I^-1 J I^-1)` from the covariance
/// `I^-1`, the score outer products `J` and the Fisher standard deviations `std` (infinite
/// where those are).
pub(crate) fn robust_std(cov: &DMatrix<f64>, j: &DMatrix<f64>, std: &[f64]) -> Vec<f64> {
    (0..std.len())
        .map(|i| {
            if !std[i].is_finite() {
                return f64::INFINITY;
            }
            // Unidentified directions (NaN covariances) do not enter.
            let row = cov.row(i).map(|v| if v.is_finite() { v } else { 0.0 });
            (&row * j * row.transpose())[(0, 0)].max(0.0).sqrt()
        })
        .collect()
}

/// `I^-1` through the eigen-decomposition of the information scaled to relative units, and
/// the parameters it cannot pin down.
pub(crate) fn covariance(
    f: &DMatrix<f64>,
    theta: &DVector<f64>,
    params: &[IdParam],
) -> (DMatrix<f64>, Vec<String>) {
    let p = theta.len();
    let scale = DVector::from_iterator(p, theta.iter().map(|v| v.abs().max(1e-9)));
    let fs = DMatrix::from_fn(p, p, |i, j| f[(i, j)] * scale[i] * scale[j]);
    let eig = SymmetricEigen::new(fs);
    let max_ev = eig.eigenvalues.iter().fold(0.0f64, |a, &b| a.max(b));
    let mut warnings = Vec::new();
    let mut inv = DMatrix::zeros(p, p);
    let mut unidentified = vec![false; p];
    for (k, &ev) in eig.eigenvalues.iter().enumerate() {
        let v = eig.eigenvectors.column(k);
        if ev <= max_ev * 1e-12 || ev <= 0.0 {
            // A direction with no information: every parameter with weight in it.
            for a in 0..p {
                if v[a].abs() > 0.1 {
                    unidentified[a] = true;
                }
            }
            continue;
        }
        inv += (v * v.transpose()) / ev;
    }
    if !inv.iter().all(|v| v.is_finite()) {
        // A non-finite information matrix: nothing is known.
        unidentified.iter_mut().for_each(|u| *u = true);
    }
    for (i, u) in unidentified.iter().enumerate() {
        if *u {
            warnings.push(format!(
                "{}: not identifiable from these experiments (the Fisher information has no weight in its direction)",
                params[i].name()
            ));
        }
    }
    let cov = DMatrix::from_fn(p, p, |i, j| {
        if unidentified[i] || unidentified[j] {
            if i == j {
                f64::INFINITY
            } else {
                f64::NAN
            }
        } else {
            inv[(i, j)] * scale[i] * scale[j]
        }
    });
    for i in 0..p {
        let rel = cov[(i, i)].max(0.0).sqrt() / scale[i];
        if rel.is_finite()
            && rel > params[i].warn_above()
            && !warnings.iter().any(|w| w.starts_with(params[i].name()))
        {
            warnings.push(format!(
                "{}: not identifiable from these experiments (standard deviation {:.0} % of its value: they carry almost no information about it)",
                params[i].name(),
                100.0 * rel
            ));
        }
    }
    (cov, warnings)
}

/// A problem whose experiments can be identified: pose measurements (an EKF problem: a
/// dead-reckoning log's `meas_*` is the dead-reckoned estimate) and one fixed robot and
/// sensor (no `randomize:` section, whose episodes each draw their own).
pub fn check_experiment_problem(
    p: &crate::problem::Problem,
    what: &str,
) -> Result<(), ConfigError> {
    if p.config().estimator.kind == crate::config::EstimatorKind::Dr {
        return Err(ConfigError::new(
            what,
            "estimator.type is dr, so its logs hold no pose measurements (meas_* is the dead-reckoned estimate); identification needs a kf problem",
        ));
    }
    if p.is_randomized() {
        return Err(ConfigError::new(
            what,
            "has a randomize: section, so every episode has its own robot and sensor noise; give the episode's own problem (Problem.episode(seed)) instead",
        ));
    }
    Ok(())
}

/// At least one parameter, none named twice or overlapping (`robot.slip` with
/// `robot.slip_r`).
pub fn check_params(params: &[IdParam]) -> Result<(), ConfigError> {
    if params.is_empty() {
        return Err(ConfigError::new("params", "name at least one parameter"));
    }
    for (i, p) in params.iter().enumerate() {
        let clash = params[..i]
            .iter()
            .any(|q| q == p || p.columns().iter().any(|c| q.columns().contains(c)));
        if clash {
            return Err(ConfigError::new(
                "params",
                format!(
                    "{} is named twice or overlaps another parameter named",
                    p.name()
                ),
            ));
        }
    }
    Ok(())
}

fn check_inputs(
    exps: &[Experiment],
    sensors: &Sensors,
    opts: &FitOptions,
) -> Result<(), ConfigError> {
    if exps.is_empty() {
        return Err(ConfigError::new(
            "logs",
            "at least one experiment log is needed",
        ));
    }
    for (i, e) in exps.iter().enumerate() {
        e.check(&format!("logs[{i}]"))?;
    }
    let total: usize = exps.iter().map(|e| e.cmd.len()).sum();
    if total > MAX_IDENTIFY_TICKS {
        return Err(ConfigError::new(
            "logs",
            format!(
                "{total} ticks in all is more than one identification reads ({MAX_IDENTIFY_TICKS})"
            ),
        ));
    }
    if !(sensors.dt.is_finite() && sensors.dt > 0.0) {
        return Err(ConfigError::new(
            "time_step",
            format!("must be > 0, got {}", sensors.dt),
        ));
    }
    check_params(&opts.params)?;
    if opts.params.contains(&IdParam::DelayTicks) {
        if opts.params.iter().all(|p| p.is_integer()) {
            return Err(ConfigError::new(
                "params",
                "robot.delay_ticks is profiled with the other parameters fitted at each candidate: name at least one more",
            ));
        }
        if opts.max_delay > MAX_DELAY_TICKS {
            return Err(ConfigError::new(
                "max_delay",
                format!(
                    "must be in [0, {MAX_DELAY_TICKS}] ticks (robot.delay_ticks' range), got {}",
                    opts.max_delay
                ),
            ));
        }
    }
    if !opts.nominal.iter().all(|v| v.is_finite() && *v >= 0.0) {
        return Err(ConfigError::new(
            "nominal",
            "the nominal model must be finite and >= 0",
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight(n: usize) -> Experiment {
        let w = Wheels::new(10.0, 10.0);
        Experiment {
            cmd: vec![w; n],
            enc: vec![w; n],
            meas: (0..n)
                .map(|k| Pose::new(0.0015 * k as f64, 0.0, 0.0))
                .collect(),
        }
    }

    fn sensors() -> Sensors {
        Sensors {
            dt: 0.01,
            max_wheel_speed: 150.0,
            delay_ticks: 0,
            motor_damping: None,
            enc_angle_noise: 0.005,
            noise_pos: 0.01,
            noise_angle: 0.03,
        }
    }

    #[test]
    fn a_set_cancel_flag_stops_the_fit_before_its_first_evaluation_ends() {
        let opts = FitOptions {
            params: IdParam::DEFAULT.to_vec(),
            nominal: [0.015, 0.09, 0.05, 0.1, 0.1],
            max_iterations: 100,
            max_delay: 0,
        };
        let exps = [straight(10_000)];
        let e = fit_cancellable(&exps, &sensors(), &opts, &AtomicBool::new(true)).unwrap_err();
        assert_eq!(e.field, "(interrupted)");
        // Not set: the same fit runs, and every estimate is inside its schema range.
        let f = fit(&exps, &sensors(), &opts).unwrap();
        for (p, v) in f.params.iter().zip(&f.values) {
            let (lo, hi) = p.schema_range();
            assert!(*v >= lo.min(1e-4) && *v <= hi, "{} = {v}", p.name());
        }
    }

    #[test]
    fn an_experiment_longer_than_the_limit_is_refused() {
        let e = straight(MAX_EXPERIMENT_TICKS + 1)
            .check("logs[0]")
            .unwrap_err();
        assert!(
            e.message.contains("more than an experiment may have"),
            "{e}"
        );
    }

    #[test]
    fn parameter_names_parse() {
        assert_eq!(
            IdParam::parse("robot.wheel_radius").unwrap(),
            IdParam::WheelRadius
        );
        assert_eq!(IdParam::parse("slip").unwrap(), IdParam::Slip);
        assert!(IdParam::parse("robot.mass")
            .unwrap_err()
            .to_string()
            .contains("robot.mass"));
    }
}

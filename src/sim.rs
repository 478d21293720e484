//! One simulation: owns the robot, estimator and controller state and the random stream, and
//! advances them one tick at a time in the order of the established implementation:
//!
//! 1. estimator: encoder prediction from the previous tick's motor outputs, then the pose
//!    measurement update ([`crate::model::estimator`]);
//! 2. reference: the planner's sample at `t = k dt`, or the last one after `planner.time`;
//! 3. controller: wheel commands from the reference, the estimate and the encoder speeds
//!    ([`crate::controller`]) — or the caller's commands;
//! 4. robot: saturation, lag, slip and kinematics ([`crate::model::robot`]);
//! 5. record: cost ([`crate::metrics`]), collision ([`crate::model::world`]) and every signal.
//!
//! The random stream is a xoshiro256++ seeded with `seed_from_u64(seed)`; each tick draws the
//! same seven numbers (two encoder normals, three measurement normals, two slip uniforms)
//! whatever the parameters, so one seed gives one noise realization for every gain setting.

use std::sync::Arc;

use nalgebra::Matrix3;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::config::Gains;
use crate::control::geometric::{ControlGains, PiState};
use crate::control::{compose, LawState};
pub use crate::control::{Command, Seen};
use crate::error::ConfigError;
use crate::math::{wrap_angle, Pose, Wheels};
use crate::metrics::{EpisodeMetrics, MetricsAccumulator, TickError};
use crate::model::estimator::EstimatorState;
use crate::model::planner::RefSample;
use crate::model::robot::{BodySpeed, RobotState};
use crate::problem::Problem;

/// Why a tick could not be taken.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error("the simulation is done ({0} ticks); reset it first")]
    Done(usize),
    #[error("wheel command must be finite, got ({0}, {1})")]
    NonFiniteCommand(f64, f64),
    #[error("log: {0} ticks is more than a log keeps ({MAX_LOG_TICKS}); run without a log")]
    LogTooLong(usize),
}

/// Most ticks a log keeps.
pub const MAX_LOG_TICKS: usize = 2_000_000;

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
        let r = &self.reference;
        let p = &self.p;
        [
            self.k as f64,
            self.t,
            self.ref_idx as f64,
            self.pose.x,
            self.pose.y,
            self.pose.theta,
            self.est.x,
            self.est.y,
            self.est.theta,
            self.hat_post.x,
            self.hat_post.y,
            self.hat_post.theta,
            self.hat_plot.x,
            self.hat_plot.y,
            self.hat_plot.theta,
            self.meas.x,
            self.meas.y,
            self.meas.theta,
            self.u_in.r,
            self.u_in.l,
            self.u_hat.r,
            self.u_hat.l,
            r.x,
            r.y,
            r.theta,
            r.vx,
            r.vy,
            r.omega,
            r.ax,
            r.ay,
            self.cmd.r,
            self.cmd.l,
            self.wheels.r,
            self.wheels.l,
            self.body.v,
            self.body.omega,
            self.pi.ir,
            self.pi.il,
            self.det_s,
            p[(0, 0)],
            p[(0, 1)],
            p[(0, 2)],
            p[(1, 0)],
            p[(1, 1)],
            p[(1, 2)],
            p[(2, 0)],
            p[(2, 1)],
            p[(2, 2)],
            self.error.cost(),
            f64::from(u8::from(self.collided)),
            self.error_legacy.cost(),
            self.err_pos,
            self.err_heading,
            self.est_error.x,
            self.est_error.y,
            self.est_error.theta,
        ]
    }
}

/// What every tick reports, recorded or not.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickOutcome {
    /// The aligned error (see [`crate::metrics`]).
    pub error: TickError,
    pub collided: bool,
}

/// One running simulation of a [`Problem`].
#[derive(Debug, Clone)]
pub struct Sim {
    /// The problem as given (its `randomize:` section, if any, draws each episode's task).
    base: Arc<Problem>,
    /// The problem of the current episode.
    problem: Arc<Problem>,
    gains: Gains,
    /// `gains` as the controller takes them.
    control_gains: ControlGains,
    seed: u64,
    k: usize,
    robot: RobotState,
    est: EstimatorState,
    /// The control law's state (PI integrators, or MPC's warm start and early solve).
    law: LawState,
    rng: Xoshiro256PlusPlus,
    metrics: MetricsAccumulator,
    seen: Seen,
    /// The estimator phase of the next tick, when [`Sim::prepare`] ran it early.
    pending: Option<Estimated>,
    /// The last tick's record when `has_last`: out of line (half a kilobyte that the fast
    /// path, which records nothing, would otherwise carry through the cache), allocated at the
    /// first recorded tick and reused.
    last: Option<Box<TickRecord>>,
    has_last: bool,
    log: Option<Vec<TickRecord>>,
    log_overflow: bool,
}

/// What a tick's estimator phase leaves for its record beyond [`Sim::seen`] (which holds the
/// estimate, its sine and cosine, and the encoder speeds).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Estimated {
    meas: Pose,
    det_s: f64,
    hat_plot: Pose,
    u_in: Wheels,
}

impl Sim {
    /// A simulation at tick 0 with the problem's gains.
    pub fn new(problem: Arc<Problem>, seed: u64) -> Self {
        let gains = problem.gains();
        let mut sim = Self {
            robot: RobotState::default(),
            est: problem
                .estimator
                .initial_state(problem.estimator_start_pose()),
            base: problem.clone(),
            problem,
            gains,
            control_gains: gains.into(),
            seed,
            k: 0,
            law: LawState::default(),
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
            metrics: MetricsAccumulator::default(),
            seen: Seen::initial(Pose::default()),
            pending: None,
            last: None,
            has_last: false,
            log: None,
            log_overflow: false,
        };
        sim.reset(seed);
        sim
    }

    /// Back to tick 0 with a new seed (and, for a randomized problem, the seed's task); keeps
    /// the current gains and the logging choice.
    pub fn reset(&mut self, seed: u64) {
        if self.base.is_randomized() {
            self.problem = self.base.episode(seed);
        }
        let p = &self.problem;
        self.seed = seed;
        self.k = 0;
        self.robot = RobotState {
            pose: p.start_pose(),
            wheels: Wheels::ZERO,
        };
        self.est = p.estimator.initial_state(p.estimator_start_pose());
        self.law.reset();
        self.rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        self.metrics = MetricsAccumulator::default();
        self.seen = Seen::initial(self.est.pose);
        self.pending = None;
        self.has_last = false;
        if let Some(log) = &mut self.log {
            log.clear();
        }
        self.log_overflow = false;
    }

    /// Keep a record of every tick from now on (see [`Sim::log`]); refused for problems longer
    /// than [`MAX_LOG_TICKS`] ticks (about 0.5 KB a tick).
    pub fn enable_log(&mut self) -> Result<(), SimError> {
        let n = self.problem.n_ticks();
        if n > MAX_LOG_TICKS {
            return Err(SimError::LogTooLong(n));
        }
        if self.log.is_none() {
            self.log = Some(Vec::with_capacity(n));
        }
        Ok(())
    }

    /// Whether every tick is recorded ([`Sim::enable_log`]).
    pub fn is_logging(&self) -> bool {
        self.log.is_some()
    }

    /// Use other gains from the next tick on (validated: finite, >= 0).
    pub fn set_gains(&mut self, gains: Gains) -> Result<(), crate::error::ConfigError> {
        gains.validate("gains")?;
        self.gains = gains;
        self.control_gains = gains.into();
        Ok(())
    }

    /// Advance one tick.
    #[inline]
    pub fn tick(&mut self, command: Command) -> Result<&TickRecord, SimError> {
        if self.done() {
            return Err(SimError::Done(self.problem.n_ticks()));
        }
        if let Command::Wheels(w) | Command::Residual(w) = command {
            if !(w.r.is_finite() && w.l.is_finite()) {
                return Err(SimError::NonFiniteCommand(w.r, w.l));
            }
        }
        self.advance::<true>(command);
        Ok(self.last.as_deref().expect("advance records the tick"))
    }

    /// Step 1 of a tick: the estimator's update from the previous motor outputs and the
    /// measurement of the current true pose.
    #[inline(always)]
    fn estimate_phase(&mut self) -> Estimated {
        let hat_plot = self.est.pose;
        let u_in = self.robot.wheels;
        let out =
            self.problem
                .estimator
                .update(&mut self.est, u_in, &self.robot.pose, &mut self.rng);
        self.seen = Seen {
            estimate: out.estimate,
            estimate_sin_cos: out.estimate_sin_cos,
            u_hat: out.u_hat,
        };
        Estimated {
            meas: out.meas,
            det_s: out.det_s,
            hat_plot,
            u_in,
        }
    }

    /// Run step 1 (the estimator) of the next tick now, so that [`Sim::seen`] is exactly what
    /// the controller will use at that tick, and whatever the law can run ahead (MPC's solve);
    /// the tick itself then skips it. The random stream and every result are the same as
    /// without it. No-op when done or already prepared.
    #[inline]
    pub fn prepare(&mut self) {
        if self.pending.is_none() && !self.done() {
            let e = self.estimate_phase();
            let p = &*self.problem;
            p.law
                .prepare(&mut self.law, &self.seen, p.reference(), self.k);
            self.pending = Some(e);
        }
    }

    /// One tick without the checks of [`Sim::tick`]; the caller guarantees `!done()` and a
    /// finite command. With `RECORD` the tick's [`TickRecord`] is kept (and logged); without,
    /// only the state and the metrics advance (the fast path of whole-episode runs).
    #[inline(always)]
    pub(crate) fn advance<const RECORD: bool>(&mut self, command: Command) -> TickOutcome {
        // 1. estimator (unless `prepare` already ran it for this tick)
        let Estimated {
            meas,
            det_s,
            hat_plot,
            u_in,
        } = match self.pending.take() {
            Some(e) => e,
            None => self.estimate_phase(),
        };
        let p = &*self.problem;
        let k = self.k;
        // 2. reference
        let ref_idx = p.reference().index_at_tick(k);
        let reference = &p.reference().samples()[ref_idx];
        // 3. the law's command (or the caller's, or both), 4. robot
        let mut fallback = false;
        let cmd = compose(command, p.law.max_wheel_speed(), || {
            let c = p.law.command(
                &mut self.law,
                &self.control_gains,
                &self.seen,
                p.reference(),
                k,
            );
            fallback = c.fallback;
            c.wheels
        });
        p.law.applied(&mut self.law, cmd);
        self.metrics.mpc_fallbacks += usize::from(fallback);
        let before = self.robot.pose;
        let body = p.robot.step(&mut self.robot, cmd, &mut self.rng);
        // 5. record
        let pose = self.robot.pose;
        let error = TickError::after_tick(&pose, p.reference(), k);
        let error_legacy = TickError::new(&pose, reference);
        let collided = p.world().collides(pose.x, pose.y, p.robot_radius());
        self.metrics.add(&error, &error_legacy, collided);
        self.k = k + 1;
        if !RECORD {
            self.has_last = false;
            return TickOutcome { error, collided };
        }
        let seen = &self.seen;
        let rec = TickRecord {
            k,
            t: k as f64 * p.dt(),
            ref_idx,
            pose,
            est: seen.estimate,
            hat_post: self.est.pose,
            hat_plot,
            meas,
            u_in,
            u_hat: seen.u_hat,
            reference: *reference,
            cmd,
            wheels: self.robot.wheels,
            body,
            pi: self.law.pi,
            det_s,
            p: self.est.p.to_matrix(),
            error,
            error_legacy,
            collided,
            err_pos: error.pos2.sqrt(),
            err_heading: wrap_angle(pose.theta - p.reference().at_tick(k + 1).theta),
            est_error: Pose::new(
                seen.estimate.x - before.x,
                seen.estimate.y - before.y,
                wrap_angle(seen.estimate.theta - before.theta),
            ),
        };
        if let Some(log) = &mut self.log {
            // A randomized episode can be longer than the problem the log was sized for.
            if log.len() < MAX_LOG_TICKS {
                log.push(rec);
            } else {
                self.log_overflow = true;
            }
        }
        match &mut self.last {
            Some(last) => **last = rec,
            None => self.last = Some(Box::new(rec)),
        }
        self.has_last = true;
        TickOutcome { error, collided }
    }

    /// Run with the controller to the end; returns the episode's metrics.
    pub fn run(&mut self) -> EpisodeMetrics {
        if self.log.is_some() {
            while !self.done() {
                self.advance::<true>(Command::Controller);
            }
        } else {
            while !self.done() {
                self.advance::<false>(Command::Controller);
            }
        }
        self.metrics()
    }

    /// The metrics of the ticks run so far (final error from the current pose).
    pub fn metrics(&self) -> EpisodeMetrics {
        self.metrics.finish(&self.robot.pose, self.problem.goal())
    }

    /// The problem of the current episode.
    pub fn problem(&self) -> &Arc<Problem> {
        &self.problem
    }
    /// The problem as given (the same as [`Sim::problem`] unless it is randomized).
    pub fn base_problem(&self) -> &Arc<Problem> {
        &self.base
    }
    pub fn gains(&self) -> Gains {
        self.gains
    }
    pub fn seed(&self) -> u64 {
        self.seed
    }
    /// Ticks taken so far (the index of the next tick).
    pub fn k(&self) -> usize {
        self.k
    }
    /// Time of the next tick, `k dt`.
    pub fn t(&self) -> f64 {
        self.k as f64 * self.problem.dt()
    }
    pub fn done(&self) -> bool {
        self.k >= self.problem.n_ticks()
    }
    /// The true pose.
    pub fn pose(&self) -> Pose {
        self.robot.pose
    }
    /// The robot's motor outputs (before slip).
    pub fn wheels(&self) -> Wheels {
        self.robot.wheels
    }
    /// The pose the controller used at the last tick (the start estimate before the first), or,
    /// after [`Sim::prepare`], the one it will use at the next tick.
    pub fn estimate(&self) -> Pose {
        self.seen.estimate
    }
    /// The estimate, its heading's sine and cosine, and the encoder speeds of [`Sim::estimate`].
    pub fn seen(&self) -> &Seen {
        &self.seen
    }

    /// The wheel command the law will give at the next tick (clipped), without advancing
    /// anything: its integrators are copied. Needs [`Sim::prepare`] to have run (`None`
    /// otherwise, or when done).
    pub fn controller_preview(&self) -> Option<Wheels> {
        self.pending.as_ref()?;
        let p = &*self.problem;
        Some(p.law.preview(
            &self.law,
            &self.control_gains,
            &self.seen,
            p.reference(),
            self.k,
        ))
    }
    /// The law's prediction from its last used solve: the poses `(x, y, th)` it planned after
    /// 1..N ticks (empty for a law that does not predict, and before the first solve).
    pub fn prediction(&self) -> &[[f64; 3]] {
        self.law.prediction()
    }
    /// The reference sample of the next tick.
    pub fn reference(&self) -> &RefSample {
        self.problem.reference().at_tick(self.k)
    }
    /// The EKF covariance (NaN for dead reckoning).
    pub fn covariance(&self) -> Matrix3<f64> {
        self.est.p.to_matrix()
    }
    pub fn pi_state(&self) -> PiState {
        self.law.pi
    }
    /// The record of the last tick, if it was recorded ([`Sim::tick`] records).
    pub fn last(&self) -> Option<&TickRecord> {
        self.last.as_deref().filter(|_| self.has_last)
    }
    /// Every tick recorded since [`Sim::enable_log`] (empty if logging is off); an error if the
    /// episode outgrew [`MAX_LOG_TICKS`].
    pub fn log(&self) -> Result<&[TickRecord], SimError> {
        if self.log_overflow {
            return Err(SimError::LogTooLong(self.k));
        }
        Ok(self.log.as_deref().unwrap_or(&[]))
    }
    /// [`Sim::set_gains`] for gains known to be valid (the gain action's, mapped between
    /// validated bounds on every step): without the check, whose field names are formatted
    /// strings (seven allocations per call).
    pub(crate) fn set_valid_gains(&mut self, gains: Gains) {
        debug_assert!(gains.validate("gains").is_ok());
        self.gains = gains;
        self.control_gains = gains.into();
    }
}

/// Run a whole problem with its controller and return every tick and the metrics.
pub fn simulate(
    problem: Arc<Problem>,
    seed: u64,
) -> Result<(Vec<TickRecord>, EpisodeMetrics), SimError> {
    let mut sim = Sim::new(problem, seed);
    sim.enable_log()?;
    let metrics = sim.run();
    sim.log()?;
    Ok((sim.log.take().unwrap_or_default(), metrics))
}

/// An error if `sim`'s current episode is a randomized task that could not be drawn (a
/// randomized problem's drawn episodes are always new problems, so the base problem itself in
/// their place means the draw failed). Costs one pointer comparison when it was drawn.
pub fn check_episode(sim: &Sim) -> Result<(), ConfigError> {
    let base = sim.base_problem();
    if base.is_randomized() && Arc::ptr_eq(base, sim.problem()) {
        return Err(base
            .try_episode(sim.seed())
            .err()
            .unwrap_or_else(|| ConfigError::new("randomize", "the episode could not be drawn")));
    }
    Ok(())
}

//! One simulation: an [`Onboard`] stack (filter, reference, law) in a simulated plant (the
//! robot's body, its sensors drawn from the truth, the world and the cost), advanced one tick
//! at a time in the order of the established implementation:
//!
//! 1. plant: the sensors' readings of the tick, drawn from the truth: the encoders from the
//!    previous tick's motor outputs, the pose measurement ([`crate::model::sensors`]);
//! 2. on board: the estimator's update from those readings ([`crate::model::estimator`]), the
//!    reference sample at `t = k dt` (the last one after `planner.time`) and the law's wheel
//!    commands ([`crate::control`]) — or the caller's commands ([`crate::onboard`]);
//! 3. plant: saturation, lag, slip and kinematics ([`crate::model::robot`]);
//! 4. world: cost ([`crate::metrics`]), collision ([`crate::model::world`]) and every signal.
//!
//! [`tick`] is that tick, the one definition, generic over the scalar: the simulator runs it
//! over `f64` and the sensitivity module over dual numbers.
//!
//! The random stream is a xoshiro256++ seeded with `seed_from_u64(seed)`; each tick draws the
//! same seven numbers (two encoder normals, three measurement normals, two slip uniforms)
//! whatever the parameters, so one seed gives one noise realization for every gain setting.

use std::sync::Arc;

use nalgebra::Matrix3;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::config::Gains;
use crate::control::geometric::PiState;
pub use crate::control::{Command, Seen};
use crate::error::ConfigError;
use crate::math::{wrap_angle, Pose, Wheels};
use crate::metrics::{EpisodeMetrics, MetricsAccumulator, TickError};
use crate::model::estimator::EstimatorState;
use crate::model::planner::RefSample;
use crate::model::robot::{BodySpeed, RobotState};
use crate::model::sensors::Readings;
pub use crate::model::Models;
use crate::onboard::{decide, Onboard};
use crate::problem::Problem;
use crate::real::Real;
pub use crate::record::{TickRecord, SIGNALS};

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

/// What every tick reports, recorded or not.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickOutcome {
    /// The aligned error (see [`crate::metrics`]).
    pub error: TickError,
    pub collided: bool,
}

/// What a tick's sensing and filtering left beyond what the law sees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Sensed<T = f64> {
    /// The pose measurement (dead reckoning: the noisy odometry the law is given).
    meas: Pose<T>,
    det_s: T,
    /// The filter's estimate before this tick's update.
    hat_plot: Pose<T>,
    /// The motor outputs the encoders read (the previous tick's).
    u_in: Wheels<T>,
}

/// What one tick produced, over a scalar.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ticked<T = f64> {
    pub cmd: Wheels<T>,
    /// The true pose before the robot's step (the pose the estimate refers to).
    pub before: Pose<T>,
    pub body: BodySpeed<T>,
    /// The pose after the step against the reference of its own time, and the legacy pairing.
    pub error: TickError<T>,
    pub error_legacy: TickError<T>,
    pub collided: bool,
}

/// The plant's readings of a tick (the sensors drawn from the truth: encoders, then the pose),
/// and the onboard filter's update from them, which sets what the law sees (`seen`).
#[inline(always)]
pub(crate) fn sense<T: Real, R: Rng + ?Sized>(
    m: &Models<'_, T>,
    robot: &RobotState<T>,
    est: &mut EstimatorState<T>,
    seen: &mut Seen<T>,
    rng: &mut R,
) -> Sensed<T> {
    let hat_plot = est.pose;
    let u_in = robot.wheels;
    let encoders = m.sensors.encoders(u_in, rng);
    let meas = m
        .sensors
        .pose(&m.estimator.measured(est, encoders, &robot.pose), rng);
    let out = m.estimator.update(
        est,
        &Readings {
            encoders,
            pose: Some(meas),
        },
    );
    *seen = Seen::from(&out);
    Sensed {
        meas,
        det_s: out.det_s,
        hat_plot,
        u_in,
    }
}

/// One tick of `problem`'s loop, the one definition over any scalar: the plant's readings and
/// the filter's update ([`sense`], unless `sensed` already holds them and `seen` what they
/// gave), the onboard law's command from what it sees at tick `k` (`law`, given the
/// reference through `problem`), the robot's step, and the world's cost and collision.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
pub(crate) fn tick<T: Real, R: Rng + ?Sized>(
    m: &Models<'_, T>,
    problem: &Problem,
    robot: &mut RobotState<T>,
    est: &mut EstimatorState<T>,
    seen: &mut Seen<T>,
    k: usize,
    sensed: Option<Sensed<T>>,
    law: impl FnOnce(&Seen<T>) -> Wheels<T>,
    rng: &mut R,
) -> (Sensed<T>, Ticked<T>) {
    let sensed = match sensed {
        Some(s) => s,
        None => sense(m, robot, est, seen, rng),
    };
    let cmd = law(seen);
    let before = robot.pose;
    let body = m.robot.step(robot, cmd, rng);
    let pose = robot.pose;
    let reference = problem.reference();
    let error = TickError::after_tick(&pose, reference, k);
    let error_legacy = TickError::new(&pose, reference.at_tick(k));
    let collided = problem
        .world()
        .collides(pose.x.re(), pose.y.re(), problem.robot_radius());
    (
        sensed,
        Ticked {
            cmd,
            before,
            body,
            error,
            error_legacy,
            collided,
        },
    )
}

/// One running simulation of a [`Problem`].
#[derive(Debug, Clone)]
pub struct Sim {
    /// The problem as given (its `randomize:` section, if any, draws each episode's task).
    base: Arc<Problem>,
    /// What the robot runs, on the problem of the current episode.
    board: Onboard,
    seed: u64,
    robot: RobotState,
    rng: Xoshiro256PlusPlus,
    metrics: MetricsAccumulator,
    /// The sensing of the next tick, when [`Sim::prepare`] ran it early.
    pending: Option<Sensed>,
    /// The last tick's record when `has_last`: out of line (half a kilobyte that the fast
    /// path, which records nothing, would otherwise carry through the cache), allocated at the
    /// first recorded tick and reused.
    last: Option<Box<TickRecord>>,
    has_last: bool,
    log: Option<Vec<TickRecord>>,
    log_overflow: bool,
}

impl Sim {
    /// A simulation at tick 0 with the problem's gains.
    pub fn new(problem: Arc<Problem>, seed: u64) -> Self {
        let mut sim = Self {
            robot: RobotState::default(),
            base: problem.clone(),
            board: Onboard::unchecked(problem),
            seed,
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
            metrics: MetricsAccumulator::default(),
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
        let problem = if self.base.is_randomized() {
            self.base.episode(seed)
        } else {
            self.board.problem.clone()
        };
        self.robot = RobotState {
            pose: problem.start_pose(),
            wheels: Wheels::ZERO,
            in_flight: Default::default(),
            motor_rate: Default::default(),
        };
        self.board.restart(problem);
        self.seed = seed;
        self.rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        self.metrics = MetricsAccumulator::default();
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
        let n = self.board.problem.n_ticks();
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
        self.board.set_gains(gains)
    }

    /// Advance one tick.
    #[inline]
    pub fn tick(&mut self, command: Command) -> Result<&TickRecord, SimError> {
        if self.done() {
            return Err(SimError::Done(self.board.problem.n_ticks()));
        }
        if let Command::Wheels(w) | Command::Residual(w) = command {
            if !(w.r.is_finite() && w.l.is_finite()) {
                return Err(SimError::NonFiniteCommand(w.r, w.l));
            }
        }
        self.advance::<true>(command);
        Ok(self.last.as_deref().expect("advance records the tick"))
    }

    /// Run the sensing of the next tick now (the plant's readings and the filter's update), so
    /// that [`Sim::seen`] is exactly what the law will use at that tick, and whatever the law
    /// can run ahead (MPC's solve); the tick itself then skips it. The random stream and every
    /// result are the same as without it. No-op when done or already prepared.
    #[inline]
    pub fn prepare(&mut self) {
        if self.pending.is_none() && !self.done() {
            let b = &mut self.board;
            let sensed = sense(
                &b.problem.models(),
                &self.robot,
                &mut b.est,
                &mut b.seen,
                &mut self.rng,
            );
            b.prepare();
            self.pending = Some(sensed);
        }
    }

    /// One tick without the checks of [`Sim::tick`]; the caller guarantees `!done()` and a
    /// finite command. With `RECORD` the tick's [`TickRecord`] is kept (and logged); without,
    /// only the state and the metrics advance (the fast path of whole-episode runs).
    #[inline(always)]
    pub(crate) fn advance<const RECORD: bool>(&mut self, command: Command) -> TickOutcome {
        let b = &mut self.board;
        let k = b.k;
        let p = &*b.problem;
        let mut fallback = false;
        let (sensed, t) = tick(
            &p.models(),
            p,
            &mut self.robot,
            &mut b.est,
            &mut b.seen,
            k,
            self.pending.take(),
            |seen| {
                let c = decide(p, &mut b.law, &b.control_gains, seen, k, command);
                fallback = c.fallback;
                c.wheels
            },
            &mut self.rng,
        );
        b.k = k + 1;
        self.metrics.fallbacks += usize::from(fallback);
        self.metrics.add(&t.error, &t.error_legacy, t.collided);
        let outcome = TickOutcome {
            error: t.error,
            collided: t.collided,
        };
        if !RECORD {
            self.has_last = false;
            return outcome;
        }
        let pose = self.robot.pose;
        let reference = p.reference();
        let ref_idx = reference.index_at_tick(k);
        let seen = &b.seen;
        let rec = TickRecord {
            k,
            t: k as f64 * p.dt(),
            ref_idx,
            pose,
            est: seen.estimate,
            hat_post: b.est.pose,
            hat_plot: sensed.hat_plot,
            meas: sensed.meas,
            u_in: sensed.u_in,
            u_hat: seen.u_hat,
            reference: reference.samples()[ref_idx],
            cmd: t.cmd,
            wheels: self.robot.wheels,
            body: t.body,
            pi: b.law.integrators(),
            det_s: sensed.det_s,
            p: b.est.p.to_matrix(),
            error: t.error,
            error_legacy: t.error_legacy,
            collided: t.collided,
            err_pos: t.error.pos2.sqrt(),
            err_heading: wrap_angle(pose.theta - reference.at_tick(k + 1).theta),
            est_error: Pose::new(
                seen.estimate.x - t.before.x,
                seen.estimate.y - t.before.y,
                wrap_angle(seen.estimate.theta - t.before.theta),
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
        outcome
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
        self.metrics
            .finish(&self.robot.pose, self.board.problem.goal())
    }

    /// The problem of the current episode.
    pub fn problem(&self) -> &Arc<Problem> {
        &self.board.problem
    }
    /// The problem as given (the same as [`Sim::problem`] unless it is randomized).
    pub fn base_problem(&self) -> &Arc<Problem> {
        &self.base
    }
    /// What the robot runs: the onboard stack in this simulation.
    pub fn onboard(&self) -> &Onboard {
        &self.board
    }
    pub fn gains(&self) -> Gains {
        self.board.gains
    }
    pub fn seed(&self) -> u64 {
        self.seed
    }
    /// Ticks taken so far (the index of the next tick).
    pub fn k(&self) -> usize {
        self.board.k
    }
    /// Time of the next tick, `k dt`.
    pub fn t(&self) -> f64 {
        self.board.t()
    }
    pub fn done(&self) -> bool {
        self.board.done()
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
        self.board.seen.estimate
    }
    /// The estimate, its heading's sine and cosine, and the encoder speeds of [`Sim::estimate`].
    pub fn seen(&self) -> &Seen {
        &self.board.seen
    }

    /// The wheel command the law will give at the next tick (clipped), without advancing
    /// anything: its integrators are copied. Needs [`Sim::prepare`] to have run (`None`
    /// otherwise, or when done).
    pub fn controller_preview(&self) -> Option<Wheels> {
        self.pending.as_ref()?;
        Some(self.board.preview())
    }
    /// The law's prediction from its last used solve: the poses `(x, y, th)` it planned after
    /// 1..N ticks (empty for a law that does not predict, and before the first solve).
    pub fn prediction(&self) -> &[[f64; 3]] {
        self.board.law.prediction()
    }
    /// The reference sample of the next tick.
    pub fn reference(&self) -> &RefSample {
        self.board.reference()
    }
    /// The EKF covariance (NaN for dead reckoning).
    pub fn covariance(&self) -> Matrix3<f64> {
        self.board.covariance()
    }
    /// The law's state (its integrators, MPC's solves and prediction).
    pub fn law_state(&self) -> &crate::control::LawState {
        &self.board.law
    }
    /// The law's wheel-loop integrators.
    pub fn pi_state(&self) -> PiState {
        self.board.law.integrators()
    }
    /// The record of the last tick, if it was recorded ([`Sim::tick`] records).
    pub fn last(&self) -> Option<&TickRecord> {
        self.last.as_deref().filter(|_| self.has_last)
    }
    /// Every tick recorded since [`Sim::enable_log`] (empty if logging is off); an error if the
    /// episode outgrew [`MAX_LOG_TICKS`].
    pub fn log(&self) -> Result<&[TickRecord], SimError> {
        if self.log_overflow {
            return Err(SimError::LogTooLong(self.board.k));
        }
        Ok(self.log.as_deref().unwrap_or(&[]))
    }
    /// [`Sim::set_gains`] for gains known to be valid (the gain action's, mapped between
    /// validated bounds on every step): without the check, whose field names are formatted
    /// strings (seven allocations per call).
    pub(crate) fn set_valid_gains(&mut self, gains: Gains) {
        self.board.set_valid_gains(gains);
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

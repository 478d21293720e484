//! What a robot runs: the filter, the reference and the control law, stepped on the robot's
//! own sensor readings. Nothing here knows the true robot, its sensors' noise or the world.
//!
//! At tick `k` (time `t = k dt`) the onboard step takes that tick's [`Readings`] (the encoder
//! speeds, the motor outputs over the last tick, and a pose measurement or none) and
//!
//! 1. updates the estimator ([`crate::model::estimator`]): the prediction from the encoders,
//!    then the measurement update when the tick has a measurement;
//! 2. takes the reference sample of `t = k dt` (the last one after `planner.time`);
//! 3. computes the law's wheel command ([`crate::control`]) from the estimate, the encoder
//!    speeds and the reference (or takes the caller's command, or adds the caller's offset:
//!    [`Command`]), clipped to `+-max_wheel_speed`.
//!
//! [`crate::sim::Sim`] is an [`Onboard`] in a simulated plant: it draws the readings from the
//! truth and calls the same step, so an [`Onboard`] fed a simulation's logged readings
//! (`ur_hat, ul_hat, meas_x, meas_y, meas_theta`) returns its commands bit for bit.
//!
//! A driver's loop, with the robot's hardware interface behind a trait of its own:
//!
//! ```
//! use std::sync::Arc;
//!
//! use diffsim::{Command, Onboard, Pose, Problem, Readings, Wheels};
//!
//! /// The robot's hardware interface (yours).
//! trait Robot {
//!     /// The encoder speeds of this tick (rad/s) and the pose measurement, if one came.
//!     fn read(&mut self) -> (f64, f64, Option<(f64, f64, f64)>);
//!     /// Send the wheel speeds (rad/s).
//!     fn write(&mut self, ur: f64, ul: f64);
//! }
//!
//! fn run(yaml: &str, robot: &mut impl Robot) -> Result<(), Box<dyn std::error::Error>> {
//!     let problem = Arc::new(Problem::from_yaml_str(yaml)?);
//!     let mut onboard = Onboard::new(problem)?;
//!     while !onboard.done() {
//!         let (ur_hat, ul_hat, pose) = robot.read();
//!         let readings = Readings {
//!             encoders: Wheels::new(ur_hat, ul_hat),
//!             pose: pose.map(|(x, y, th)| Pose::new(x, y, th)),
//!         };
//!         // The law's command (or Command::Wheels / Command::Residual). A NaN reading is an
//!         // error and no command: stop the motors.
//!         match onboard.step(&readings, Command::Controller) {
//!             Ok(cmd) => robot.write(cmd.wheels.r, cmd.wheels.l),
//!             Err(e) => {
//!                 robot.write(0.0, 0.0);
//!                 return Err(e.into());
//!             }
//!         }
//!     }
//!     robot.write(0.0, 0.0);
//!     Ok(())
//! }
//!
//! /// A robot that stands still and sees itself at the origin, every other tick.
//! struct Still(usize, Vec<(f64, f64)>);
//! impl Robot for Still {
//!     fn read(&mut self) -> (f64, f64, Option<(f64, f64, f64)>) {
//!         self.0 += 1;
//!         (0.0, 0.0, (self.0 % 2 == 1).then_some((0.0, 0.0, 0.0)))
//!     }
//!     fn write(&mut self, ur: f64, ul: f64) {
//!         self.1.push((ur, ul));
//!     }
//! }
//!
//! let yaml = std::fs::read_to_string(concat!(
//!     env!("CARGO_MANIFEST_DIR"),
//!     "/diffsim_env/problems/feasible.yaml"
//! ))?;
//! let mut robot = Still(0, vec![]);
//! run(&yaml, &mut robot)?;
//! assert_eq!(robot.1.len(), 502); // 501 ticks, then the motors stopped
//! assert_eq!(robot.1.last(), Some(&(0.0, 0.0)));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use std::sync::Arc;

use nalgebra::Matrix3;

use crate::config::Gains;
use crate::control::geometric::ControlGains;
use crate::control::{Command, KnobSetting, LawCommand, LawState, Seen};
use crate::error::ConfigError;
use crate::math::{Pose, Wheels};
use crate::model::estimator::{EstimatorOutput, EstimatorState};
use crate::model::planner::RefSample;
pub use crate::model::sensors::Readings;
use crate::problem::Problem;
pub use crate::record::{onboard_signals, OnboardRecord, ONBOARD_COLUMNS};

/// Why an onboard step was refused (nothing reaches the motors).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OnboardError {
    #[error("the run is done ({0} ticks); reset it first")]
    Done(usize),
    #[error("{0}: must be finite, got {1}")]
    NonFinite(&'static str, f64),
    #[error("{0}")]
    Order(&'static str),
}

fn finite(name: &'static str, v: f64) -> Result<(), OnboardError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(OnboardError::NonFinite(name, v))
    }
}

/// The onboard stack of one problem (one task): estimator state, law state, gains, tick.
#[derive(Debug, Clone)]
pub struct Onboard {
    pub(crate) problem: Arc<Problem>,
    pub(crate) gains: Gains,
    /// `gains` as the law takes them.
    pub(crate) control_gains: ControlGains,
    pub(crate) k: usize,
    pub(crate) est: EstimatorState,
    /// The control law's state (PI integrators, or MPC's warm start and early solve).
    pub(crate) law: LawState,
    /// What the law uses at the current tick (after the filter's update).
    pub(crate) seen: Seen,
    /// `det S` of the last update (NaN without a measurement, and for dead reckoning).
    pub(crate) det_s: f64,
    /// Whether [`Onboard::sense`] ran for the current tick (only the public two-step use).
    sensed: bool,
}

/// The law's command at tick `k` from what it sees (or the caller's command, or both: the one
/// rule of [`Command::compose`]); tells the law what the robot was given. The onboard step's law half,
/// the one definition for [`Onboard::step`] and the simulator's tick.
#[inline(always)]
pub(crate) fn decide(
    problem: &Problem,
    law: &mut LawState,
    gains: &ControlGains,
    seen: &Seen,
    k: usize,
    command: Command,
) -> LawCommand {
    let own = if command.needs_law() {
        problem
            .law
            .command(law, gains, seen, problem.reference(), k)
    } else {
        LawCommand {
            wheels: Wheels::ZERO,
            fallback: false,
        }
    };
    let wheels = command.compose(problem.law.max_wheel_speed(), own.wheels);
    let fallback = own.fallback;
    problem.law.applied(law, wheels);
    LawCommand { wheels, fallback }
}

impl Onboard {
    /// The onboard stack of `problem` at tick 0 with its gains. A randomized problem is
    /// refused (a robot runs one task): draw one with [`Problem::try_episode`] first.
    pub fn new(problem: Arc<Problem>) -> Result<Self, ConfigError> {
        if problem.is_randomized() {
            return Err(ConfigError::new(
                "problem",
                "it has a randomize: section and a robot runs one task; draw one first \
                 (Problem.episode(seed))",
            ));
        }
        Ok(Self::unchecked(problem))
    }

    /// [`Onboard::new`] for any problem (the simulator's, whose episodes are drawn tasks).
    pub(crate) fn unchecked(problem: Arc<Problem>) -> Self {
        let gains = problem.gains();
        let est = problem
            .estimator
            .initial_state(problem.estimator_start_pose());
        Self {
            seen: Seen::initial(est.pose),
            est,
            problem,
            gains,
            control_gains: gains.into(),
            k: 0,
            law: LawState::default(),
            det_s: f64::NAN,
            sensed: false,
        }
    }

    /// Back to tick 0 on `problem` (the same, or the next episode's task); keeps the gains
    /// and the law's allocations.
    pub(crate) fn restart(&mut self, problem: Arc<Problem>) {
        self.problem = problem;
        self.k = 0;
        self.est = self
            .problem
            .estimator
            .initial_state(self.problem.estimator_start_pose());
        self.law.reset();
        self.seen = Seen::initial(self.est.pose);
        self.det_s = f64::NAN;
        self.sensed = false;
    }

    /// Back to tick 0; keeps the gains.
    pub fn reset(&mut self) {
        self.restart(self.problem.clone());
    }

    /// The filter's update from a tick's readings (the onboard step's first half); sets what
    /// the law sees.
    #[inline(always)]
    pub(crate) fn filter(&mut self, readings: &Readings) -> EstimatorOutput {
        let out = self.problem.estimator.update(&mut self.est, readings);
        self.seen = Seen::from(&out);
        self.det_s = out.det_s;
        out
    }

    /// The law's half of the step at the current tick; advances the tick.
    #[inline(always)]
    fn command_now(&mut self, command: Command) -> LawCommand {
        let c = decide(
            &self.problem,
            &mut self.law,
            &self.control_gains,
            &self.seen,
            self.k,
            command,
        );
        self.k += 1;
        c
    }

    /// The first half of a step: the tick's readings checked (not done, every number finite)
    /// and the filter's update from them; then the law can be previewed
    /// ([`Onboard::preview`]) and observed before [`Onboard::act`] commands the tick. A
    /// second call for the same tick is refused.
    pub fn sense(&mut self, readings: &Readings) -> Result<(), OnboardError> {
        if self.done() {
            return Err(OnboardError::Done(self.problem.n_ticks()));
        }
        if self.sensed {
            return Err(OnboardError::Order(
                "this tick's readings were given already; act() commands it",
            ));
        }
        finite("encoders[0]", readings.encoders.r)?;
        finite("encoders[1]", readings.encoders.l)?;
        if let Some(m) = readings.pose {
            finite("measurement[0]", m.x)?;
            finite("measurement[1]", m.y)?;
            finite("measurement[2]", m.theta)?;
        }
        self.filter(readings);
        self.prepare();
        self.sensed = true;
        Ok(())
    }

    /// The second half of a step: the tick's command (the law's, the caller's, or the law's
    /// plus the caller's offset: [`Command`]), clipped; advances to the next tick. Needs
    /// [`Onboard::sense`] for this tick first.
    pub fn act(&mut self, command: Command) -> Result<LawCommand, OnboardError> {
        if !self.sensed {
            return Err(if self.done() {
                OnboardError::Done(self.problem.n_ticks())
            } else {
                OnboardError::Order("no readings for this tick: sense() comes first")
            });
        }
        if let Command::Wheels(w) | Command::Residual(w) = command {
            finite("wheel_cmd[0]", w.r)?;
            finite("wheel_cmd[1]", w.l)?;
        }
        self.sensed = false;
        Ok(self.command_now(command))
    }

    /// One onboard step: the tick's readings in, the wheel command (rad/s, clipped) out.
    pub fn step(
        &mut self,
        readings: &Readings,
        command: Command,
    ) -> Result<LawCommand, OnboardError> {
        if let Command::Wheels(w) | Command::Residual(w) = command {
            finite("wheel_cmd[0]", w.r)?;
            finite("wheel_cmd[1]", w.l)?;
        }
        self.sense(readings)?;
        self.act(command)
    }

    /// The record of the step just taken (after [`Onboard::act`]): tick `k`, its readings and
    /// its command `c`, with the filter's and the law's state now.
    pub fn record(&self, readings: &Readings, c: LawCommand) -> OnboardRecord {
        let k = self.k - 1;
        let reference = self.problem.reference();
        let ref_idx = reference.index_at_tick(k);
        let pi = self.law.integrators();
        OnboardRecord {
            k,
            t: k as f64 * self.problem.dt(),
            ref_idx,
            readings: *readings,
            est: self.seen.estimate,
            hat_post: self.est.pose,
            reference: reference.samples()[ref_idx],
            cmd: c.wheels,
            fallback: c.fallback,
            integrators: (pi.ir, pi.il),
            det_s: self.det_s,
            p: self.est.p.to_matrix(),
        }
    }

    /// Use other gains from the next tick on (validated: finite, >= 0).
    pub fn set_gains(&mut self, gains: Gains) -> Result<(), ConfigError> {
        gains.validate("gains")?;
        self.set_valid_gains(gains);
        Ok(())
    }

    /// Use other values of the law's knobs (in the order of [`crate::control::Knobs`]:
    /// the geometric law's seven gains, MPC's weights and, cascaded, its wheel loops' four
    /// gains) from the next tick on; errors name
    /// `knobs[i]` / `knobs.name`.
    pub fn set_knobs(&mut self, values: &[f64]) -> Result<(), ConfigError> {
        let p = &self.problem;
        // The gains as set are the base (cascaded MPC's knobs include its wheel loops' gains).
        let mut base = p.config().clone();
        base.controller.gains = self.gains;
        match p.law.apply_knobs(&base, values, "knobs")? {
            KnobSetting::Gains(g) => self.set_valid_gains(g),
            KnobSetting::Config(cfg) => {
                let gains = cfg.controller.gains;
                self.problem = Arc::new(p.with_knob_config(*cfg));
                self.set_valid_gains(gains);
            }
        }
        Ok(())
    }

    /// The law's knobs with their values now (the gains as set, or MPC's weights).
    pub fn knobs(&self) -> crate::control::Knobs {
        let mut cfg = self.problem.config().clone();
        cfg.controller.gains = self.gains;
        self.problem.law.knobs(&cfg)
    }

    /// [`Onboard::set_gains`] for gains known to be valid.
    #[inline]
    pub(crate) fn set_valid_gains(&mut self, gains: Gains) {
        debug_assert!(gains.validate("gains").is_ok());
        self.gains = gains;
        self.control_gains = gains.into();
    }

    /// Run ahead what the law can once the filter has updated for the current tick (MPC's
    /// solve); changes no result.
    #[inline]
    pub(crate) fn prepare(&mut self) {
        let p = &*self.problem;
        p.law
            .prepare(&mut self.law, &self.seen, p.reference(), self.k);
    }

    /// The command the law would give at the current tick, after the filter's update
    /// ([`Onboard::sense`]), without advancing anything.
    pub fn preview(&self) -> Wheels {
        let p = &*self.problem;
        p.law.preview(
            &self.law,
            &self.control_gains,
            &self.seen,
            p.reference(),
            self.k,
        )
    }

    pub fn problem(&self) -> &Arc<Problem> {
        &self.problem
    }
    pub fn gains(&self) -> Gains {
        self.gains
    }
    /// The tick the next step takes.
    pub fn k(&self) -> usize {
        self.k
    }
    /// Time of the next step, `k dt`.
    pub fn t(&self) -> f64 {
        self.k as f64 * self.problem.dt()
    }
    pub fn done(&self) -> bool {
        self.k >= self.problem.n_ticks()
    }
    /// The pose the law used at the last step (the start estimate before the first).
    pub fn estimate(&self) -> Pose {
        self.seen.estimate
    }
    /// The estimate, its heading's sine and cosine, and the encoder speeds the law uses.
    pub fn seen(&self) -> &Seen {
        &self.seen
    }
    /// The filter's covariance (NaN for dead reckoning).
    pub fn covariance(&self) -> Matrix3<f64> {
        self.est.p.to_matrix()
    }
    /// The filter's internal estimate.
    pub fn filter_estimate(&self) -> Pose {
        self.est.pose
    }
    /// The reference sample of the next step.
    pub fn reference(&self) -> &RefSample {
        self.problem.reference().at_tick(self.k)
    }
    /// The law's state (its integrators, its prediction).
    pub fn law_state(&self) -> &LawState {
        &self.law
    }
}

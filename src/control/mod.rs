//! The control laws: what turns the estimate, the encoder speeds and the reference into wheel
//! commands.
//!
//! [`ControlLaw`] is one enum with a variant per law (static dispatch, no trait object in the
//! tick): the geometric pose law with wheel PI loops ([`geometric`]) and model-predictive
//! control ([`mpc`]), whose fallback to the geometric command lives inside its variant. A
//! simulation keeps one [`LawState`] that holds whatever the active law needs (the PI
//! integrators; MPC's warm start, scratch and early solve, allocated once and kept across
//! resets), so [`crate::sim::Sim`], the RL environments, residual actions and the metrics call
//! the law without asking which one runs.
//!
//! Every law returns wheel commands clipped to `+-max_wheel_speed`; [`Command::compose`] is the
//! one rule that combines them with a caller's command.

pub mod geometric;
pub mod mpc;

use serde::Serialize;

use crate::config::{Gains, ProblemConfig, GAIN_NAMES};
use crate::error::ConfigError;
use crate::math::{Pose, Wheels};
use crate::model::estimator::EstimatorOutput;
use crate::model::params::PhysParams;
use crate::model::planner::Reference;
use crate::real::Real;

use geometric::{ControlGains, Controller, PiState};
use mpc::{Inner, Mpc, MpcState};

/// Who commands the wheels this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// The problem's control law.
    Controller,
    /// These wheel speeds (rad/s) instead of the law; its state (PI integrators, MPC's warm
    /// start) does not advance.
    Wheels(Wheels),
    /// The law's command plus this offset (rad/s).
    Residual(Wheels),
}

/// What the controller sees at a tick: the estimate of the pose, its heading's sine and
/// cosine, and the encoder speeds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Seen<T = f64> {
    pub estimate: Pose<T>,
    /// `(sin, cos)` of `estimate.theta`.
    pub estimate_sin_cos: (T, T),
    pub u_hat: Wheels<T>,
}

impl<T: Real> Seen<T> {
    /// Before the first tick: the start estimate, no encoder speed.
    pub fn initial(estimate: Pose<T>) -> Self {
        Self {
            estimate,
            estimate_sin_cos: estimate.theta.sin_cos(),
            u_hat: Wheels::lift(Wheels::ZERO),
        }
    }
}

impl<T: Real> From<&EstimatorOutput<T>> for Seen<T> {
    #[inline(always)]
    fn from(out: &EstimatorOutput<T>) -> Self {
        Self {
            estimate: out.estimate,
            estimate_sin_cos: out.estimate_sin_cos,
            u_hat: out.u_hat,
        }
    }
}

/// A law over another scalar, for the dual-number runs ([`crate::analysis::sensitivity`]):
/// its model and knobs from parameters of that scalar, and its state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DifferentiableLaw<T> {
    controller: Controller<T>,
    gains: ControlGains<T>,
    pi: PiState<T>,
}

impl<T: Real> DifferentiableLaw<T> {
    /// The command of tick `k` (clipped); advances the law's state.
    #[inline]
    pub fn command(&mut self, seen: &Seen<T>, reference: &Reference, k: usize) -> Wheels<T> {
        self.controller.command(
            &self.gains,
            &mut self.pi,
            &seen.estimate,
            seen.estimate_sin_cos,
            reference.at_tick(k),
            seen.u_hat,
        )
    }
}

impl Command {
    /// Whether the robot's command needs the law's own ([`Command::compose`]).
    #[inline(always)]
    pub fn needs_law(self) -> bool {
        !matches!(self, Self::Wheels(_))
    }

    /// The command the robot is given: the law's own `law` (already clipped), the caller's,
    /// or the law's plus the caller's offset, clipped to `+-max`. The one definition of that
    /// rule, over any scalar; `law` is read only when [`Command::needs_law`].
    #[inline(always)]
    pub fn compose<T: Real>(self, max: f64, law: Wheels<T>) -> Wheels<T> {
        match self {
            Self::Controller => law,
            Self::Wheels(w) => Wheels::lift(w).clip(max),
            Self::Residual(w) => Wheels::new(law.r + w.r, law.l + w.l).clip(max),
        }
    }
}

/// A problem's control law, fixed for its episodes (the knobs a simulation may change, the
/// gains, are passed in).
// One law per simulation, held inline (no indirection on the tick): MPC's variant is the
// larger by its model of the robot.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum ControlLaw {
    /// The geometric pose law with wheel PI loops.
    Geometric(Controller),
    /// Model-predictive control; a solve that does not converge takes `fallback`'s command
    /// (the geometric law with the problem's gains) and is counted.
    Mpc { mpc: Mpc, fallback: Controller },
}

/// The law's state in one simulation.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LawState {
    /// The PI integrators of the geometric law (MPC's fallback advances them).
    pub pi: PiState,
    /// MPC's warm start and scratch, out of line (a few hundred bytes of vector headers that
    /// the geometric law's ticks would otherwise carry through the cache): allocated at MPC's
    /// first solve, never for the geometric law.
    mpc: Option<Box<MpcState>>,
    /// MPC's command for the next tick when [`ControlLaw::prepare`] solved it early (`None`
    /// inside: the solve did not converge).
    early: Option<Option<Wheels>>,
    /// Whether this tick's command came from a converged MPC solve (its warm start is kept
    /// once the robot is given the command).
    solved: bool,
    /// Cascaded MPC's wheel-speed reference of this tick (MPC's own command, which its rate
    /// term compares the next one with; the robot is given the PI loops' output).
    reference: Option<Wheels>,
}

impl LawState {
    /// Back to the start of an episode (allocations are kept).
    pub fn reset(&mut self) {
        self.pi = PiState::default();
        if let Some(m) = &mut self.mpc {
            m.reset();
        }
        self.early = None;
        self.solved = false;
        self.reference = None;
    }

    /// MPC's solves since the episode's start (0 for the geometric law): a tick that takes
    /// its plan's next command (`resolve_every`) or another caller's command solves nothing.
    pub fn mpc_solves(&self) -> usize {
        self.mpc.as_deref().map_or(0, MpcState::solves)
    }

    /// MPC's kept plan: its commands from the tick of its solve, one a tick of the horizon
    /// (empty for the geometric law and before the first solve).
    pub fn mpc_plan(&self) -> &[[f64; 2]] {
        self.mpc.as_deref().map_or(&[], MpcState::plan)
    }

    /// The poses `(x, y, th)` the law predicted after 1..N ticks at its last used solve (empty
    /// for a law that does not predict, and before the first solve).
    pub fn prediction(&self) -> &[[f64; 3]] {
        self.mpc.as_deref().map_or(&[], MpcState::predicted)
    }

    /// The wheel loops' integrators `(I_r, I_l)` (the geometric law's; MPC's fallback advances
    /// them).
    pub fn integrators(&self) -> PiState {
        self.pi
    }

    /// MPC's state, allocated at its first use.
    fn mpc_state(&mut self) -> &mut MpcState {
        self.mpc.get_or_insert_with(Box::default)
    }
}

/// What a law's command did this tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawCommand {
    /// The wheel command, clipped to the limit.
    pub wheels: Wheels,
    /// Whether it is the geometric fallback of a law whose own solve failed.
    pub fallback: bool,
}

/// What a law lets tuning change: its knobs' names and values, and the field of the
/// schema they come from.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Knobs {
    /// `"gains"` (the geometric law's seven gains) or `"mpc_weights"` (MPC's four weights).
    pub key: &'static str,
    /// The schema's field: `controller.gains` or `controller.mpc`.
    pub field: &'static str,
    pub names: Vec<&'static str>,
    pub values: Vec<f64>,
}

/// What a row of knob values changes ([`ControlLaw::apply_knobs`]).
#[derive(Debug, Clone, PartialEq)]
pub enum KnobSetting {
    /// The gains a simulation runs with: the problem's own simulations take them as they are
    /// (`Sim::set_gains`), nothing is rebuilt.
    Gains(Gains),
    /// The problem's configuration with the law's knobs changed: its law is rebuilt from it.
    Config(Box<ProblemConfig>),
}

impl ControlLaw {
    /// The law `cfg` configures.
    pub fn from_config(cfg: &ProblemConfig) -> Self {
        let geometric = Controller::from_config(cfg);
        match cfg.controller.mpc() {
            Some(m) => Self::Mpc {
                mpc: Mpc::from_config(cfg, &m),
                fallback: geometric,
            },
            None => Self::Geometric(geometric),
        }
    }

    /// The law's name as the schema spells it (`controller.type`).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Geometric(_) => "geometric",
            Self::Mpc { .. } => "mpc",
        }
    }

    /// The geometric law: the law itself, or MPC's fallback.
    pub fn geometric(&self) -> &Controller {
        match self {
            Self::Geometric(c) | Self::Mpc { fallback: c, .. } => c,
        }
    }

    /// MPC, when it is the law.
    pub fn mpc(&self) -> Option<&Mpc> {
        match self {
            Self::Mpc { mpc, .. } => Some(mpc),
            Self::Geometric(_) => None,
        }
    }

    /// Whether the law's command is differentiable by the dual-number runs
    /// (the sensitivity module's): the geometric law is; an MPC solve's derivatives (through
    /// its active set) are not built.
    pub fn is_differentiable(&self) -> bool {
        matches!(self, Self::Geometric(_))
    }

    /// An error naming `problem` unless [`ControlLaw::is_differentiable`].
    pub fn check_differentiable(&self) -> Result<(), ConfigError> {
        if self.is_differentiable() {
            Ok(())
        } else {
            Err(ConfigError::new(
                "problem",
                format!(
                    "its controller is {} (controller.type: {}): sensitivities differentiate \
                     the geometric law only",
                    self.name().to_uppercase(),
                    self.name()
                ),
            ))
        }
    }

    /// The law over the scalar of `params` (its model and gains from them), at the start of an
    /// episode; an error naming `problem` for a law that is not differentiable.
    pub fn differentiable<T: Real>(
        &self,
        params: &PhysParams<T>,
        cfg: &ProblemConfig,
    ) -> Result<DifferentiableLaw<T>, ConfigError> {
        self.check_differentiable()?;
        Ok(DifferentiableLaw {
            controller: Controller::from_params(params, cfg),
            gains: params.gains,
            pi: PiState::default(),
        })
    }

    /// Whether the law's command is the seven gains' (an action that sets gains acts on it).
    pub fn is_set_by_gains(&self) -> bool {
        matches!(self, Self::Geometric(_))
    }

    /// The wheel-speed limit every command is clipped to.
    pub fn max_wheel_speed(&self) -> f64 {
        self.geometric().max_wheel_speed()
    }

    /// What tuning may change, with the values of `cfg`.
    pub fn knobs(&self, cfg: &ProblemConfig) -> Knobs {
        match self {
            Self::Geometric(_) => Knobs {
                key: "gains",
                field: "controller.gains",
                names: GAIN_NAMES.to_vec(),
                values: cfg.controller.gains.to_array().to_vec(),
            },
            Self::Mpc { mpc, .. } => {
                let m = mpc.config();
                let mut names = m.weight_names().to_vec();
                let mut values = m.knob_weights();
                if m.inner == Inner::Pi {
                    names.extend_from_slice(&GAIN_NAMES[3..]);
                    values.extend_from_slice(&cfg.controller.gains.to_array()[3..]);
                }
                Knobs {
                    key: "mpc_weights",
                    field: "controller.mpc",
                    names,
                    values,
                }
            }
        }
    }

    /// These knob values (in the order of [`ControlLaw::knobs`]), validated, as what they
    /// change: gains, which a simulation takes as it runs (`Sim::set_gains`; the geometric
    /// law's knobs), or the problem's configuration (MPC's weights live in its law). Errors
    /// name `arg[i]` / `arg.name`.
    pub fn apply_knobs(
        &self,
        cfg: &ProblemConfig,
        values: &[f64],
        arg: &str,
    ) -> Result<KnobSetting, ConfigError> {
        let knobs = self.knobs(cfg);
        if values.len() != knobs.names.len() {
            return Err(ConfigError::new(
                arg,
                format!(
                    "needs {} values ({}), got {}",
                    knobs.names.len(),
                    knobs.names.join(", "),
                    values.len()
                ),
            ));
        }
        match self {
            Self::Geometric(_) => {
                let mut g = [0.0; 7];
                g.copy_from_slice(values);
                let gains = Gains::from_array(g);
                gains.validate(arg)?;
                Ok(KnobSetting::Gains(gains))
            }
            Self::Mpc { mpc, .. } => {
                let nw = mpc.config().weight_names().len();
                let m = mpc.config().with_knob_weights(&values[..nw]);
                m.validate().map_err(|e| ConfigError {
                    field: e.field.replace("controller.mpc.", &format!("{arg}.")),
                    ..e
                })?;
                let mut cfg = cfg.clone();
                if m.inner == Inner::Pi {
                    // The wheel loops' four gains, in controller.gains (the fallback's too).
                    let mut g = cfg.controller.gains.to_array();
                    g[3..].copy_from_slice(&values[nw..]);
                    let gains = Gains::from_array(g);
                    gains.validate(arg)?;
                    cfg.controller.gains = gains;
                }
                cfg.controller.mpc = Some(m);
                Ok(KnobSetting::Config(Box::new(cfg)))
            }
        }
    }

    /// `cfg` with these knob values (in the order of [`ControlLaw::knobs`]), validated; errors
    /// name `arg[i]` / `arg.name`.
    pub fn with_knobs(
        &self,
        cfg: &ProblemConfig,
        values: &[f64],
        arg: &str,
    ) -> Result<ProblemConfig, ConfigError> {
        Ok(match self.apply_knobs(cfg, values, arg)? {
            KnobSetting::Gains(gains) => {
                let mut cfg = cfg.clone();
                cfg.controller.gains = gains;
                cfg
            }
            KnobSetting::Config(cfg) => *cfg,
        })
    }

    /// Run ahead what the law can do once the estimator phase of tick `k` is known: MPC solves
    /// early (the solve is used, or dropped, at the tick; it changes nothing unless used).
    #[inline]
    pub fn prepare(&self, st: &mut LawState, seen: &Seen, reference: &Reference, k: usize) {
        if let Self::Mpc { mpc, .. } = self {
            st.early = Some(mpc.solve(st.mpc_state(), reference, k, &seen.estimate, seen.u_hat));
        }
    }

    /// The law's command for tick `k` (clipped); advances its state. MPC uses its early solve
    /// if [`ControlLaw::prepare`] ran, else solves now, and falls back to the geometric law
    /// with `gains` when the solve did not converge.
    #[inline(always)]
    pub fn command(
        &self,
        st: &mut LawState,
        gains: &ControlGains,
        seen: &Seen,
        reference: &Reference,
        k: usize,
    ) -> LawCommand {
        let geometric = |c: &Controller, pi: &mut PiState| {
            c.command(
                gains,
                pi,
                &seen.estimate,
                seen.estimate_sin_cos,
                reference.at_tick(k),
                seen.u_hat,
            )
        };
        match self {
            Self::Geometric(c) => LawCommand {
                wheels: geometric(c, &mut st.pi),
                fallback: false,
            },
            Self::Mpc { mpc, fallback } => {
                let solve = match st.early.take() {
                    Some(s) => s,
                    None => mpc.solve(st.mpc_state(), reference, k, &seen.estimate, seen.u_hat),
                };
                st.solved = solve.is_some();
                match solve {
                    Some(w) => LawCommand {
                        wheels: match mpc.config().inner {
                            Inner::None => w,
                            Inner::Pi => {
                                st.reference = Some(w);
                                fallback.wheel_loops(gains, &mut st.pi, w, seen.u_hat)
                            }
                        },
                        fallback: false,
                    },
                    None => LawCommand {
                        wheels: geometric(fallback, &mut st.pi),
                        fallback: true,
                    },
                }
            }
        }
    }

    /// The robot was given `cmd` this tick (whoever commanded it): MPC keeps it (cascaded,
    /// its own reference when it commanded) for its rate term and, if it came from this tick's solve, that solve as its warm start; an early
    /// solve not used is dropped.
    #[inline]
    pub fn applied(&self, st: &mut LawState, cmd: Wheels) {
        if let Self::Mpc { mpc, .. } = self {
            let solved = st.solved;
            let own = st.reference.take().unwrap_or(cmd);
            mpc.applied(st.mpc_state(), own, solved);
        }
        st.early = None;
        st.solved = false;
        st.reference = None;
    }

    /// The command the law would give at tick `k` after [`ControlLaw::prepare`], without
    /// advancing anything (the integrators are copied).
    pub fn preview(
        &self,
        st: &LawState,
        gains: &ControlGains,
        seen: &Seen,
        reference: &Reference,
        k: usize,
    ) -> Wheels {
        if let Some(Some(c)) = st.early {
            return match self.mpc().map(|m| m.config().inner) {
                Some(Inner::Pi) => {
                    let mut pi = st.pi;
                    self.geometric().wheel_loops(gains, &mut pi, c, seen.u_hat)
                }
                Some(Inner::None) | None => c,
            };
        }
        let mut pi = st.pi;
        self.geometric().command(
            gains,
            &mut pi,
            &seen.estimate,
            seen.estimate_sin_cos,
            reference.at_tick(k),
            seen.u_hat,
        )
    }
}

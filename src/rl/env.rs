//! The reinforcement-learning view of a [`Sim`]: how actions become commands, what the agent
//! observes, and the reward. One implementation for the single Gymnasium environments and
//! the batch engine.
//!
//! **Actions** (`a` in `[-1, 1]^n`, clipped):
//! - [`ActionKind::Wheels`]: `(u_r, u_l) = a * max_wheel_speed`, sent instead of the controller;
//! - [`ActionKind::Residual`]: `a * residual_scale * max_wheel_speed`, added to the
//!   controller's command (a small correction of a working controller, not a second one);
//! - [`ActionKind::Gains`]: seven gains, each log-linear on either side of `g0`:
//!   `g = g0 (high / g0)^a` for `a >= 0` and `g = g0 (low / g0)^(-a)` for `a < 0`, so `g = g0`
//!   exactly at `a = 0`, `low` at `-1`, `high` at `+1`, and equal steps in `a` are equal
//!   factors (linear instead on a side whose bound or `g0` is 0). Default bounds
//!   `[g0 / GAIN_SPAN, g0 * GAIN_SPAN]`.
//!
//! One step holds the action for `decision_ticks` ticks (fewer if the episode ends).
//!
//! **Observation** (float32), from what the robot knows (the estimate, the encoders, the plan),
//! with `e` the estimate the controller uses at the next tick `k` (its estimator step is run
//! before the observation, see [`Sim::prepare`]) and `r_k` the reference of that tick:
//!
//! | index | signal |
//! |---|---|
//! | 0, 1 | `x_e`, `y_e`: `r_k - e` in the estimate's frame (m) |
//! | 2, 3 | `sin`, `cos` of `wrap(theta_ref - theta_e)` |
//! | 4, 5 | `v_ref` (m/s), `omega_ref` (rad/s) of `r_k` |
//! | 6, 7 | encoder wheel speeds `u_hat_r`, `u_hat_l` / `max_wheel_speed` (of the last motor output) |
//! | 8 .. 8+2L | for each lookahead offset `d`: `r_{k+d} - e` in the estimate's frame (m) |
//! | 8+2L | fraction of the episode left, `1 - k / N` |
//! | then (gains only) | the current gains as the action that sets them (`[-1, 1]`) |
//! | then (residual only) | the controller's command for tick `k`, `u_r, u_l / max_wheel_speed`: what the action is added to |
//!
//! **Reward** per step: `-reward_scale * sum c_k` over the step's ticks ([`crate::metrics`]),
//! minus `action_penalty * |a - a_prev|^2`; a step that ends in a collision also pays
//! `collision_penalty + reward_scale * c_last * (ticks left)`, the ticks it skips charged at
//! the collision tick's cost, so that crashing is never cheaper than driving on (with
//! `baseline_reward`, each skipped tick `j` pays `max(c_last, b_j) - b_j >= 0`: never cheaper
//! than the baseline driving on).
//! With `baseline_reward`, each tick's cost is paid relative to `b_k`, the cost of the same
//! tick under the problem's own controller on the same task and the same random numbers (the
//! simulator draws the same numbers whatever the actions): `-reward_scale * sum (c_k - b_k)`.
//! `b_k` depends on the episode's seed only, not on the actions, so the best policy is the
//! same; what changes is the variance of the returns, which no longer carry how hard the task
//! and its noise are, only what the actions changed (a control variate).
//! **Termination**: a collision with an obstacle or the bounds.
//! **Truncation**: the end of `sim_time`.

use std::sync::Arc;

use serde::{Deserialize, Deserializer, Serialize};

use crate::config::{Gains, GAIN_NAMES, MAX_TICKS};
use crate::control::geometric::TrackingError;
use crate::limits::{num, MAX_GAIN, MAX_REWARD_WEIGHT};
use crate::metrics::EpisodeMetrics;
use crate::onboard::Onboard;
use crate::problem::Problem;
use crate::sim::check_episode;
use crate::sim::{Command, Sim};
use crate::Wheels;

/// What the action commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ActionKind {
    Wheels,
    Residual,
    Gains,
}

impl ActionKind {
    /// The kind's name, as the bindings spell it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Wheels => "wheels",
            Self::Residual => "residual",
            Self::Gains => "gains",
        }
    }
}

/// A bad environment setting or input, naming the argument.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{arg}: {message}")]
pub struct EnvError {
    pub arg: String,
    pub message: String,
}

impl EnvError {
    pub fn new(arg: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            arg: arg.into(),
            message: message.into(),
        }
    }
}

/// The environment's settings (shared by every copy of it).
#[derive(Debug, Clone, PartialEq)]
pub struct EnvSpec {
    pub kind: ActionKind,
    /// Ticks per step, >= 1.
    pub decision_ticks: usize,
    /// Reward = `-reward_scale * sum c_k` (> 0).
    pub reward_scale: f64,
    /// Weight of `|a - a_prev|^2` (>= 0).
    pub action_penalty: f64,
    /// Subtracted once when a step ends in a collision (>= 0).
    pub collision_penalty: f64,
    /// Tick offsets of the reference points in the observation.
    pub lookahead: Vec<usize>,
    /// Gain bounds for [`ActionKind::Gains`] (`low <= g0 <= high`).
    pub gain_low: [f64; 7],
    pub gain_high: [f64; 7],
    /// [`ActionKind::Residual`]: the correction at `|a| = 1`, as a fraction of
    /// `max_wheel_speed` (in `(0, 1]`).
    pub residual_scale: f64,
    /// Pay costs relative to the problem's own controller on the same task and noise.
    pub baseline_reward: bool,
}

/// The environment's settings as the user gives them: every setting of [`EnvSpec`] but the
/// action kind, each `None` keeping its default ([`EnvSpec::new`]). The one list of them: the
/// Python bindings deserialize their keyword arguments into it (serde), and the Python package
/// reads its field names (`EnvCore.settings_fields`); [`EnvSettings::spec`] applies and
/// validates them, naming the argument of any error.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvSettings {
    /// Ticks per step (default 1, or 10 for gain actions).
    #[serde(deserialize_with = "opt_count")]
    pub decision_ticks: Option<usize>,
    /// Default 1.
    pub reward_scale: Option<f64>,
    /// Default 0.
    pub action_penalty: Option<f64>,
    /// Default 10.
    pub collision_penalty: Option<f64>,
    /// Default [`DEFAULT_LOOKAHEAD`].
    #[serde(deserialize_with = "opt_counts")]
    pub lookahead: Option<Vec<usize>>,
    /// Default [`default_gain_bounds`].
    #[serde(deserialize_with = "opt_seven")]
    pub gain_low: Option<[f64; 7]>,
    #[serde(deserialize_with = "opt_seven")]
    pub gain_high: Option<[f64; 7]>,
    /// Residual actions only; default [`DEFAULT_RESIDUAL_SCALE`].
    pub residual_scale: Option<f64>,
    /// Default false.
    pub baseline_reward: Option<bool>,
}

/// [`EnvSettings`]' fields in order, each with the kind of value it takes (`count`: an
/// integer >= 0; `counts`: a list of them; `real`; `reals7`: seven numbers; `bool`), for the
/// bindings to check types before the values are checked here. A test holds it to the struct.
pub const SETTING_FIELDS: [(&str, &str); 9] = [
    ("decision_ticks", "count"),
    ("reward_scale", "real"),
    ("action_penalty", "real"),
    ("collision_penalty", "real"),
    ("lookahead", "counts"),
    ("gain_low", "reals7"),
    ("gain_high", "reals7"),
    ("residual_scale", "real"),
    ("baseline_reward", "bool"),
];

/// A count given as any integer: a negative one is refused, naming the value.
fn count_of<E: serde::de::Error>(v: i128) -> Result<usize, E> {
    usize::try_from(v).map_err(|_| E::custom(format!("must be a non-negative integer, got {v}")))
}

fn opt_count<'de, D: Deserializer<'de>>(d: D) -> Result<Option<usize>, D::Error> {
    Option::<i128>::deserialize(d)?.map(count_of).transpose()
}

fn opt_counts<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Vec<usize>>, D::Error> {
    Option::<Vec<i128>>::deserialize(d)?
        .map(|v| v.into_iter().map(count_of).collect())
        .transpose()
}

fn opt_seven<'de, D: Deserializer<'de>>(d: D) -> Result<Option<[f64; 7]>, D::Error> {
    Option::<Vec<f64>>::deserialize(d)?
        .map(|v| {
            <[f64; 7]>::try_from(v.as_slice()).map_err(|_| {
                serde::de::Error::custom(format!("expected 7 numbers, got {}", v.len()))
            })
        })
        .transpose()
}

impl EnvSettings {
    /// The spec of `kind` on `problem` with these settings, validated.
    pub fn spec(&self, kind: ActionKind, problem: &Problem) -> Result<EnvSpec, EnvError> {
        let mut spec = EnvSpec::new(kind, problem);
        if let Some(v) = self.residual_scale {
            if kind != ActionKind::Residual {
                return Err(EnvError::new(
                    "residual_scale",
                    "only residual actions (residual=True) have a scale",
                ));
            }
            spec.residual_scale = v;
        }
        let s = self.clone();
        spec.decision_ticks = s.decision_ticks.unwrap_or(spec.decision_ticks);
        spec.reward_scale = s.reward_scale.unwrap_or(spec.reward_scale);
        spec.action_penalty = s.action_penalty.unwrap_or(spec.action_penalty);
        spec.collision_penalty = s.collision_penalty.unwrap_or(spec.collision_penalty);
        spec.lookahead = s.lookahead.unwrap_or(spec.lookahead);
        spec.gain_low = s.gain_low.unwrap_or(spec.gain_low);
        spec.gain_high = s.gain_high.unwrap_or(spec.gain_high);
        spec.baseline_reward = s.baseline_reward.unwrap_or(spec.baseline_reward);
        spec.validate(problem)?;
        Ok(spec)
    }
}

/// Default lookahead offsets, in ticks.
pub const DEFAULT_LOOKAHEAD: [usize; 3] = [10, 25, 50];

/// Default range of a gain action, as a factor on either side of `g0`.
pub const GAIN_SPAN: f64 = 16.0;

/// Default residual scale (a fraction of `max_wheel_speed`), chosen by experiment (README).
pub const DEFAULT_RESIDUAL_SCALE: f64 = 0.25;

/// Default gain bounds around `g0`: `[g0 / GAIN_SPAN, g0 * GAIN_SPAN]`, or `[0, 1]` for a
/// gain given as 0 (at most [`MAX_GAIN`]).
pub fn default_gain_bounds(g0: Gains) -> ([f64; 7], [f64; 7]) {
    let g = g0.to_array();
    (
        g.map(|v| v / GAIN_SPAN),
        g.map(|v| {
            if v > 0.0 {
                (v * GAIN_SPAN).min(MAX_GAIN)
            } else {
                1.0
            }
        }),
    )
}

/// Where `g` lies between `g0` (0) and `end` (1) on the action's scale: logarithmic when
/// both are positive, linear otherwise.
/// `ln_end` is `ln(end / g0)`, which an environment computes once per episode.
fn gain_fraction(g: f64, g0: f64, end: f64, ln_end: f64) -> f64 {
    if end == g0 {
        0.0
    } else if g0 > 0.0 && end > 0.0 && g > 0.0 {
        (g / g0).ln() / ln_end
    } else {
        (g - g0) / (end - g0)
    }
}

impl EnvSpec {
    /// The defaults for `kind` on `problem`: 1 tick per step for wheel actions, 10 for gains.
    pub fn new(kind: ActionKind, problem: &Problem) -> Self {
        let (gain_low, gain_high) = default_gain_bounds(problem.gains());
        Self {
            kind,
            decision_ticks: if kind == ActionKind::Gains { 10 } else { 1 },
            reward_scale: 1.0,
            action_penalty: 0.0,
            collision_penalty: 10.0,
            lookahead: DEFAULT_LOOKAHEAD.to_vec(),
            gain_low,
            gain_high,
            residual_scale: DEFAULT_RESIDUAL_SCALE,
            baseline_reward: false,
        }
    }

    /// Check the settings against the problem.
    pub fn validate(&self, problem: &Problem) -> Result<(), EnvError> {
        if self.kind == ActionKind::Gains && !problem.law().is_set_by_gains() {
            return Err(EnvError::new(
                "problem",
                "its controller is MPC (controller.type: mpc), and the gain action sets the \
                 geometric law's seven gains; act on MPC's commands with DiffDriveWheels-v0 and \
                 residual=True instead",
            ));
        }
        if self.decision_ticks == 0 {
            return Err(EnvError::new("decision_ticks", "must be >= 1, got 0"));
        }
        for (name, v, strict) in [
            ("reward_scale", self.reward_scale, true),
            ("action_penalty", self.action_penalty, false),
            ("collision_penalty", self.collision_penalty, false),
        ] {
            if !v.is_finite() || v < 0.0 || (strict && v == 0.0) {
                let want = if strict { "> 0" } else { ">= 0" };
                return Err(EnvError::new(
                    name,
                    format!("must be finite and {want}, got {v}"),
                ));
            }
            if v > MAX_REWARD_WEIGHT {
                return Err(EnvError::new(
                    name,
                    format!("must be <= {}, got {}", num(MAX_REWARD_WEIGHT), num(v)),
                ));
            }
        }
        let rs = self.residual_scale;
        if !(rs.is_finite() && rs > 0.0 && rs <= 1.0) {
            return Err(EnvError::new(
                "residual_scale",
                format!("must be in (0, 1] (a fraction of max_wheel_speed), got {rs}"),
            ));
        }
        if self.decision_ticks > MAX_TICKS {
            return Err(EnvError::new(
                "decision_ticks",
                format!("must be <= {MAX_TICKS}, got {}", self.decision_ticks),
            ));
        }
        if self.lookahead.len() > 64 {
            return Err(EnvError::new("lookahead", "at most 64 points"));
        }
        if let Some(d) = self.lookahead.iter().find(|&&d| d > MAX_TICKS) {
            return Err(EnvError::new(
                "lookahead",
                format!("offsets must be <= {MAX_TICKS} ticks, got {d}"),
            ));
        }
        if self.kind == ActionKind::Gains {
            let g0 = problem.gains().to_array();
            for i in 0..7 {
                let (lo, hi) = (self.gain_low[i], self.gain_high[i]);
                let name = GAIN_NAMES[i];
                if !(lo.is_finite() && hi.is_finite()) || lo < 0.0 {
                    return Err(EnvError::new(
                        "gain_bounds",
                        format!("{name}: bounds must be finite and >= 0, got [{lo}, {hi}]"),
                    ));
                }
                if hi > MAX_GAIN {
                    return Err(EnvError::new(
                        "gain_high",
                        format!(
                            "{name}: must be <= {} (the largest gain), got {}",
                            num(MAX_GAIN),
                            num(hi)
                        ),
                    ));
                }
                if !(lo <= g0[i] && g0[i] <= hi) {
                    return Err(EnvError::new(
                        "gain_bounds",
                        format!(
                            "{name}: [{lo}, {hi}] must contain the problem's gain {}",
                            g0[i]
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    pub fn action_dim(&self) -> usize {
        match self.kind {
            ActionKind::Gains => 7,
            ActionKind::Wheels | ActionKind::Residual => 2,
        }
    }

    pub fn obs_dim(&self) -> usize {
        9 + 2 * self.lookahead.len()
            + match self.kind {
                ActionKind::Gains => 7,
                ActionKind::Residual => 2,
                ActionKind::Wheels => 0,
            }
    }

    /// Per-column bounds of the observation: `[-1, 1]` for the heading error's sine and cosine,
    /// the scaled gains and the controller's scaled command, `[0, 1]` for the time left,
    /// unbounded (infinite, as Gymnasium's own environments declare them) elsewhere; every
    /// observation is finite.
    pub fn obs_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        let n = self.obs_dim();
        let mut low = vec![f32::NEG_INFINITY; n];
        let mut high = vec![f32::INFINITY; n];
        for i in [2, 3] {
            (low[i], high[i]) = (-1.0, 1.0);
        }
        let t = 8 + 2 * self.lookahead.len();
        (low[t], high[t]) = (0.0, 1.0);
        for i in t + 1..n {
            (low[i], high[i]) = (-1.0, 1.0);
        }
        (low, high)
    }

    /// What action `a` does on `problem` (see the module doc): the command of the ticks it is
    /// held for, and for gain actions the gains it sets. The one action mapping of the
    /// environments and of a policy on board.
    #[inline]
    pub fn decision(&self, problem: &Problem, action: &[f32]) -> (Command, Option<Gains>) {
        let umax = problem.config().robot.max_wheel_speed;
        let clip = |v: f32| f64::from(v).clamp(-1.0, 1.0);
        match self.kind {
            ActionKind::Wheels => (
                Command::Wheels(Wheels::new(clip(action[0]) * umax, clip(action[1]) * umax)),
                None,
            ),
            ActionKind::Residual => {
                let u = self.residual_scale * umax;
                (
                    Command::Residual(Wheels::new(clip(action[0]) * u, clip(action[1]) * u)),
                    None,
                )
            }
            ActionKind::Gains => (
                Command::Controller,
                Some(self.gains_for(problem.gains(), action)),
            ),
        }
    }

    /// Write the observation of `board`'s current tick into `obs` (length
    /// [`EnvSpec::obs_dim`]), after the filter's update of that tick: from what the robot
    /// knows, so that the environments and a policy on board observe through this one
    /// function. `preview` gives the law's command for the tick (only residual actions
    /// observe it, and only they pay for it); `gain_logs` is [`EnvSpec::gain_logs`] at the
    /// problem's gains.
    #[inline]
    pub fn observe(
        &self,
        board: &Onboard,
        preview: impl FnOnce() -> Wheels,
        gain_logs: &[[f64; 2]; 7],
        obs: &mut [f32],
    ) {
        let p = board.problem();
        let seen = board.seen();
        let e = seen.estimate;
        let (s, c) = seen.estimate_sin_cos;
        let k = board.k();
        let reference = p.reference();
        let r = reference.at_tick(k);
        let umax = p.config().robot.max_wheel_speed;
        let err = TrackingError::with_sin_cos(&e, (s, c), r);
        obs[0] = err.ex as f32;
        obs[1] = err.ey as f32;
        obs[2] = err.sin_e as f32;
        obs[3] = err.cos_e as f32;
        obs[4] = r.v as f32;
        obs[5] = r.omega as f32;
        obs[6] = (seen.u_hat.r / umax) as f32;
        obs[7] = (seen.u_hat.l / umax) as f32;
        let mut i = 8;
        for &d in &self.lookahead {
            let q = TrackingError::with_sin_cos(&e, (s, c), reference.at_tick(k.saturating_add(d)));
            obs[i] = q.ex as f32;
            obs[i + 1] = q.ey as f32;
            i += 2;
        }
        let n = p.n_ticks();
        obs[i] = (1.0 - k as f64 / n as f64) as f32;
        i += 1;
        if self.kind == ActionKind::Residual {
            let c = preview();
            obs[i] = (c.r / umax) as f32;
            obs[i + 1] = (c.l / umax) as f32;
        }
        if self.kind == ActionKind::Gains {
            let g = board.gains().to_array();
            let g0 = p.gains().to_array();
            for j in 0..7 {
                obs[i + j] = self.gain_action_logs(j, g0[j], g[j], gain_logs[j]) as f32;
            }
        }
    }

    /// Gains for a gain action (clipped to `[-1, 1]`); see the module doc.
    pub fn gains_for(&self, g0: Gains, action: &[f32]) -> Gains {
        let g0 = g0.to_array();
        let mut g = [0.0; 7];
        for i in 0..7 {
            let a = f64::from(action[i]).clamp(-1.0, 1.0);
            let (t, end) = if a >= 0.0 {
                (a, self.gain_high[i])
            } else {
                (-a, self.gain_low[i])
            };
            g[i] = if t == 0.0 {
                g0[i]
            } else if t == 1.0 {
                end
            } else if g0[i] > 0.0 && end > 0.0 {
                (g0[i] * (end / g0[i]).powf(t)).clamp(self.gain_low[i], self.gain_high[i])
            } else {
                (1.0 - t) * g0[i] + t * end
            };
        }
        Gains::from_array(g)
    }

    /// The action in `[-1, 1]` of gain `i` at `g` (the inverse of [`EnvSpec::gains_for`]).
    pub fn gain_action(&self, i: usize, g0: f64, g: f64) -> f64 {
        self.gain_action_logs(i, g0, g, self.gain_logs_of(i, g0))
    }

    /// `ln(low / g0)` and `ln(high / g0)` of gain `i` (used only where both are positive).
    fn gain_logs_of(&self, i: usize, g0: f64) -> [f64; 2] {
        [(self.gain_low[i] / g0).ln(), (self.gain_high[i] / g0).ln()]
    }

    /// [`EnvSpec::gain_action`] with [`EnvSpec::gain_logs_of`] given.
    fn gain_action_logs(&self, i: usize, g0: f64, g: f64, logs: [f64; 2]) -> f64 {
        let a = if g >= g0 {
            gain_fraction(g, g0, self.gain_high[i], logs[1])
        } else {
            -gain_fraction(g, g0, self.gain_low[i], logs[0])
        };
        a.clamp(-1.0, 1.0)
    }

    /// [`EnvSpec::gain_logs_of`] of every gain at the problem's gains `g0` (zeros, unused, for
    /// the other action kinds).
    pub fn gain_logs(&self, g0: Gains) -> [[f64; 2]; 7] {
        if self.kind != ActionKind::Gains {
            return [[0.0; 2]; 7];
        }
        let g0 = g0.to_array();
        std::array::from_fn(|i| self.gain_logs_of(i, g0[i]))
    }
}

/// What one step gave.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StepOutcome {
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
}

/// One environment: a [`Sim`] behind actions, observations and rewards.
#[derive(Debug, Clone)]
pub struct Env {
    sim: Sim,
    spec: Arc<EnvSpec>,
    prev_action: [f32; 7],
    over: bool,
    /// The seed of the last explicit reset and the episodes since (see [`Env::reset_next`]).
    base_seed: u64,
    episode: u64,
    /// The actions of the current episode, `action_dim` numbers each (see [`Env::history`]).
    actions: Vec<f32>,
    /// The step of the current episode at which logging started, if it is on.
    log_from: Option<usize>,
    /// Whether `actions` records the actions (a [`crate::rl::batch::Batch`] records them for
    /// all its environments at once instead: one contiguous copy per step).
    record: bool,
    /// With [`EnvSpec::baseline_reward`]: the baseline's cumulative cost, `B_k = b_0 + ...
    /// + b_{k-1}` for `k = 0 ..= N`.
    baseline: Vec<f64>,
    /// The gain observation's logarithms of the bounds at the episode's gains (computed once
    /// per episode instead of on every step: the same numbers).
    gain_logs: [[f64; 2]; 7],
}

/// All an [`Env`] needs to be rebuilt exactly where it is (pickling, copying to another
/// process): the simulation is deterministic, so the seed of the episode and its actions so
/// far determine every bit of its state. Replaying costs one step per action taken
/// (about 0.1 us per tick) and avoids serializing the simulator's internals.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EnvHistory {
    /// The seed of the last explicit reset.
    pub base_seed: u64,
    /// Episodes since that reset (the current episode's seed is
    /// [`episode_seed`]`(base_seed, episode)`).
    pub episode: u64,
    /// The actions of the current episode in order, `action_dim` numbers each.
    pub actions: Vec<f32>,
    /// The step at which logging started (`Some(0)`: from the episode's start), or `None`.
    pub log_from: Option<usize>,
}

/// The seed of episode `episode` after an explicit reset with `base` (episode 0 is `base`).
pub fn episode_seed(base: u64, episode: u64) -> u64 {
    if episode == 0 {
        return base;
    }
    // splitmix64 of the pair: well spread, cheap, and the same in the single env and the batch.
    let mut z = base ^ episode.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// What the `left` ticks a collision skips are charged, so that ending early is never cheaper
/// than going on: each at the collision tick's cost `c`; with a baseline (`tail`, its
/// cumulative costs from the collision on, `B_k1 .. B_N`), each tick `j` at `max(c, b_j) - b_j`,
/// its cost net of the baseline's, which is never a credit.
fn skipped_ticks_charge(c: f64, left: usize, tail: Option<&[f64]>) -> f64 {
    match tail {
        Some(tail) => tail
            .windows(2)
            .map(|w| c.max(w[1] - w[0]) - (w[1] - w[0]))
            .sum(),
        None => c * left as f64,
    }
}

impl Env {
    pub fn new(problem: Arc<Problem>, spec: Arc<EnvSpec>, seed: u64) -> Result<Self, EnvError> {
        spec.validate(&problem)?;
        Ok(Self {
            gain_logs: spec.gain_logs(problem.gains()),
            sim: Sim::new(problem, seed),
            spec,
            prev_action: [0.0; 7],
            over: false,
            base_seed: seed,
            episode: 0,
            actions: Vec::new(),
            log_from: None,
            record: true,
            baseline: Vec::new(),
        })
    }

    pub fn spec(&self) -> &Arc<EnvSpec> {
        &self.spec
    }
    pub fn sim(&self) -> &Sim {
        &self.sim
    }
    /// Record every tick from now on (see [`Sim::log`]); for replays, not for training.
    pub fn enable_log(&mut self) -> Result<(), crate::sim::SimError> {
        self.sim.enable_log()?;
        if self.log_from.is_none() {
            self.log_from = Some(self.steps());
        }
        Ok(())
    }

    /// Steps taken in the current episode (counted only while recording).
    pub fn steps(&self) -> usize {
        self.actions.len() / self.spec.action_dim()
    }

    /// Stop (or resume) keeping the episode's actions in this environment; [`Env::history`]
    /// then has no actions, and whoever turned it off keeps them
    /// ([`crate::rl::batch::Batch::history`]).
    pub(crate) fn set_recording(&mut self, on: bool) {
        self.record = on;
        self.actions.clear();
    }

    /// What [`Env::replay`] needs to rebuild this environment exactly as it is now.
    pub fn history(&self) -> EnvHistory {
        EnvHistory {
            base_seed: self.base_seed,
            episode: self.episode,
            actions: self.actions.clone(),
            log_from: self.log_from,
        }
    }

    /// Rebuild the state of [`Env::history`]: start its episode and take its actions again
    /// (bit for bit the same state, observation and log); writes the current observation.
    pub fn replay(&mut self, h: &EnvHistory, obs: &mut [f32]) -> Result<(), EnvError> {
        let n = self.spec.action_dim();
        if !h.actions.len().is_multiple_of(n) {
            return Err(EnvError::new(
                "history",
                format!(
                    "expected a multiple of {n} action numbers, got {}",
                    h.actions.len()
                ),
            ));
        }
        let steps = h.actions.len() / n;
        if h.log_from.is_some_and(|s| s > steps) {
            return Err(EnvError::new(
                "history",
                "logging starts after the last step",
            ));
        }
        self.base_seed = h.base_seed;
        self.episode = h.episode;
        self.start_episode(episode_seed(h.base_seed, h.episode), obs)?;
        for (i, a) in h.actions.chunks_exact(n).enumerate() {
            if h.log_from == Some(i) {
                self.enable_log()
                    .map_err(|e| EnvError::new("history", e.to_string()))?;
            }
            self.check_action(a)
                .map_err(|e| EnvError::new("history", e.message))?;
            if self.over {
                return Err(EnvError::new(
                    "history",
                    format!("{} actions after the episode's end", steps - i),
                ));
            }
            self.step_unchecked(a, obs);
        }
        if h.log_from == Some(steps) {
            self.enable_log()
                .map_err(|e| EnvError::new("history", e.to_string()))?;
        }
        Ok(())
    }
    /// Whether the episode has ended (terminated or truncated).
    pub fn is_over(&self) -> bool {
        self.over
    }

    /// Start an episode from `seed`; writes the first observation. Later
    /// [`Env::reset_next`] calls continue from this seed. An error (and an episode that is
    /// over) if the seed's randomized task cannot be drawn.
    pub fn reset(&mut self, seed: u64, obs: &mut [f32]) -> Result<(), EnvError> {
        self.base_seed = seed;
        self.episode = 0;
        self.start_episode(seed, obs)
    }

    /// Start the next episode of the seed sequence: [`episode_seed`]`(seed, n)` for the n-th
    /// episode after the last [`Env::reset`].
    pub fn reset_next(&mut self, obs: &mut [f32]) -> Result<(), EnvError> {
        self.episode += 1;
        self.start_episode(episode_seed(self.base_seed, self.episode), obs)
    }

    fn start_episode(&mut self, seed: u64, obs: &mut [f32]) -> Result<(), EnvError> {
        let g0 = self.sim.base_problem().gains();
        self.sim.reset(seed);
        if let Err(e) = check_episode(&self.sim) {
            self.over = true;
            obs.fill(0.0);
            return Err(EnvError::new(e.field, e.message));
        }
        // Gains are part of the episode: back to the problem's own (validated with it).
        self.sim.set_valid_gains(g0);
        self.gain_logs = self.spec.gain_logs(self.sim.problem().gains());
        if self.spec.baseline_reward {
            self.run_baseline();
        }
        self.prev_action = [0.0; 7];
        self.over = false;
        self.actions.clear();
        self.log_from = self.sim.is_logging().then_some(0);
        self.sim.prepare();
        self.observe(obs);
        Ok(())
    }

    /// The cumulative costs of the problem's controller on this episode (a copy of the fresh
    /// episode run to its end; the same random numbers, since every tick draws the same).
    fn run_baseline(&mut self) {
        let mut copy = self.sim.clone();
        self.baseline.clear();
        self.baseline.reserve(copy.problem().n_ticks() + 1);
        let mut total = 0.0;
        self.baseline.push(total);
        while !copy.done() {
            total += copy.advance::<false>(Command::Controller).error.cost();
            self.baseline.push(total);
        }
    }

    /// Check an action: length and finiteness.
    pub fn check_action(&self, action: &[f32]) -> Result<(), EnvError> {
        let n = self.spec.action_dim();
        if action.len() != n {
            return Err(EnvError::new(
                "action",
                format!("expected {n} numbers, got {}", action.len()),
            ));
        }
        if let Some(v) = action.iter().find(|v| !v.is_finite()) {
            return Err(EnvError::new("action", format!("must be finite, got {v}")));
        }
        Ok(())
    }

    /// One step; writes the next observation.
    pub fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<StepOutcome, EnvError> {
        self.check_action(action)?;
        if self.over {
            return Err(EnvError::new(
                "step",
                "the episode is over; call reset() first",
            ));
        }
        Ok(self.step_unchecked(action, obs))
    }

    /// [`Env::step`] for an action already checked and an episode not over.
    #[inline]
    pub(crate) fn step_unchecked(&mut self, action: &[f32], obs: &mut [f32]) -> StepOutcome {
        let spec = &*self.spec;
        let (command, gains) = spec.decision(self.sim.problem(), action);
        if let Some(g) = gains {
            // Bounds are finite, >= 0 and at most MAX_GAIN (validated), so the mapped gains
            // are valid: no check (it allocates) on every step.
            self.sim.set_valid_gains(g);
        }
        let mut cost = 0.0;
        let mut last_cost = 0.0;
        let mut collided = false;
        let record = self.sim.is_logging();
        let k0 = self.sim.k();
        for _ in 0..spec.decision_ticks {
            let t = if record {
                self.sim.advance::<true>(command)
            } else {
                self.sim.advance::<false>(command)
            };
            last_cost = t.error.cost();
            cost += last_cost;
            if t.collided {
                collided = true;
                break;
            }
            if self.sim.done() {
                break;
            }
        }
        let n = spec.action_dim();
        if self.record {
            self.actions.extend_from_slice(&action[..n]);
        }
        let mut change = 0.0;
        for (prev, &a) in self.prev_action[..n].iter_mut().zip(action) {
            let d = f64::from(a) - f64::from(*prev);
            change += d * d;
            *prev = a;
        }
        let mut reward = -spec.reward_scale * cost - spec.action_penalty * change;
        let k1 = self.sim.k();
        if let (Some(b0), Some(b1)) = (self.baseline.get(k0), self.baseline.get(k1)) {
            // The baseline's cost of the same ticks.
            reward += spec.reward_scale * (b1 - b0);
        }
        if collided {
            let left = self.sim.problem().n_ticks() - k1;
            let tail = self.baseline.get(k1..).filter(|_| spec.baseline_reward);
            reward -= spec.collision_penalty
                + spec.reward_scale * skipped_ticks_charge(last_cost, left, tail);
        }
        let terminated = collided;
        let truncated = !terminated && self.sim.done();
        self.over = terminated || truncated;
        if !self.over {
            self.sim.prepare();
        }
        self.observe(obs);
        StepOutcome {
            reward,
            terminated,
            truncated,
        }
    }

    /// Write the observation of the current state into `obs` (length [`EnvSpec::obs_dim`]).
    #[inline]
    pub fn observe(&self, obs: &mut [f32]) {
        let sim = &self.sim;
        self.spec.observe(
            sim.onboard(),
            || sim.controller_preview().unwrap_or(Wheels::ZERO),
            &self.gain_logs,
            obs,
        );
    }

    /// Metrics of the episode so far.
    pub fn metrics(&self) -> EpisodeMetrics {
        self.sim.metrics()
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A bundled problem, by name.
    pub(crate) fn problem(name: &str) -> Arc<Problem> {
        let path = format!(
            "{}/diffsim_env/problems/{name}.yaml",
            env!("CARGO_MANIFEST_DIR")
        );
        Arc::new(Problem::from_path(path).unwrap())
    }

    fn episode(env: &mut Env, action: &[f32], seed: u64) -> (f64, usize, StepOutcome) {
        let mut obs = vec![0.0; env.spec().obs_dim()];
        env.reset(seed, &mut obs).unwrap();
        let (mut ret, mut steps) = (0.0, 0);
        loop {
            let out = env.step(action, &mut obs).unwrap();
            assert!(obs.iter().all(|v| v.is_finite()));
            ret += out.reward;
            steps += 1;
            if out.terminated || out.truncated {
                return (ret, steps, out);
            }
        }
    }

    #[test]
    fn settings_fields_are_the_structs_and_errors_name_them() {
        let full = EnvSettings {
            decision_ticks: Some(3),
            reward_scale: Some(2.0),
            action_penalty: Some(0.5),
            collision_penalty: Some(1.0),
            lookahead: Some(vec![1, 2]),
            gain_low: Some([0.0; 7]),
            gain_high: Some([1.0; 7]),
            residual_scale: Some(0.5),
            baseline_reward: Some(true),
        };
        let yaml = serde_norway::to_string(&full).unwrap();
        let keys: Vec<&str> = yaml
            .lines()
            .filter(|l| !l.starts_with(['-', ' ']))
            .filter_map(|l| l.split(':').next())
            .collect();
        let names: Vec<&str> = SETTING_FIELDS.iter().map(|f| f.0).collect();
        assert_eq!(keys, names);
        let back: EnvSettings = serde_norway::from_str(&yaml).unwrap();
        assert_eq!(back, full);
        // Nothing given: the defaults of EnvSpec::new.
        let p = problem("feasible");
        let none: EnvSettings = serde_norway::from_str("{}").unwrap();
        assert_eq!(
            none.spec(ActionKind::Gains, &p).unwrap(),
            EnvSpec::new(ActionKind::Gains, &p)
        );
        // Errors name the argument.
        let bad = |text: &str| {
            serde_norway::from_str::<EnvSettings>(text)
                .unwrap_err()
                .to_string()
        };
        assert!(bad("decision_ticks: -1").contains("must be a non-negative integer, got -1"));
        assert!(bad("gain_low: [1, 2]").contains("expected 7 numbers, got 2"));
        assert!(bad("reward_scal: 1").contains("unknown field"));
        let residual = EnvSettings {
            residual_scale: Some(0.5),
            ..EnvSettings::default()
        };
        let zero_scale = EnvSettings {
            reward_scale: Some(0.0),
            ..EnvSettings::default()
        };
        for (e, arg) in [(residual, "residual_scale"), (zero_scale, "reward_scale")] {
            assert_eq!(e.spec(ActionKind::Wheels, &p).unwrap_err().arg, arg);
        }
    }

    #[test]
    fn zero_gain_action_is_the_default_controller() {
        let p = problem("feasible");
        let spec = Arc::new(EnvSpec::new(ActionKind::Gains, &p));
        let mut env = Env::new(p.clone(), spec, 0).unwrap();
        let (ret, steps, out) = episode(&mut env, &[0.0; 7], 9);
        assert!(out.truncated && !out.terminated);
        assert_eq!(steps, p.n_ticks().div_ceil(10));
        let m = Sim::new(p.clone(), 9).run();
        assert_eq!(env.metrics(), m);
        // Reward is minus the summed cost.
        assert!((ret + m.tracking_cost * m.ticks as f64).abs() < 1e-9);
        // The action after the episode is refused.
        let mut obs = vec![0.0; env.spec().obs_dim()];
        assert_eq!(env.step(&[0.0; 7], &mut obs).unwrap_err().arg, "step");
    }

    #[test]
    fn baseline_reward_is_the_cost_relative_to_the_problems_controller() {
        let p = problem("random_tracks");
        for kind in [ActionKind::Residual, ActionKind::Wheels] {
            let mut spec = EnvSpec::new(kind, &p);
            spec.decision_ticks = 7;
            let plain = Arc::new(spec.clone());
            spec.baseline_reward = true;
            let relative = Arc::new(spec);
            let (mut a, mut b) = (
                Env::new(p.clone(), plain, 0).unwrap(),
                Env::new(p.clone(), relative, 0).unwrap(),
            );
            let action = [0.3f32, -0.2];
            let (ra, _, _) = episode(&mut a, &action, 5);
            let (rb, _, _) = episode(&mut b, &action, 5);
            // The difference of the returns is the baseline's own episode cost.
            let mut sim = Sim::new(p.clone(), 5);
            let m = sim.run();
            let base = m.tracking_cost * m.ticks as f64;
            assert!(
                (rb - ra - base).abs() < 1e-9 * base.max(1.0),
                "{kind:?}: {ra} {rb} {base}"
            );
        }
        // Action 0 of a residual policy is the baseline itself: every reward is 0.
        let mut spec = EnvSpec::new(ActionKind::Residual, &p);
        spec.baseline_reward = true;
        let mut env = Env::new(p.clone(), Arc::new(spec), 0).unwrap();
        let mut obs = vec![0.0; env.spec().obs_dim()];
        env.reset(8, &mut obs).unwrap();
        for _ in 0..100 {
            // (up to the rounding of the baseline's running sum)
            assert!(env.step(&[0.0, 0.0], &mut obs).unwrap().reward.abs() < 1e-15);
        }
    }

    #[test]
    fn the_gain_observation_is_the_inverse_map_bit_for_bit() {
        // The observation reads the bounds' logarithms computed once per episode: the same
        // numbers as `gain_action`, on both problems (with a gain given as 0, linear).
        for name in ["feasible", "tune_benchmark"] {
            let p = problem(name);
            let spec = Arc::new(EnvSpec::new(ActionKind::Gains, &p));
            let mut env = Env::new(p.clone(), spec.clone(), 0).unwrap();
            let d = spec.obs_dim();
            let mut obs = vec![0.0f32; d];
            env.reset(3, &mut obs).unwrap();
            let g0 = p.gains().to_array();
            for s in 0..20 {
                let a: Vec<f32> = (0..7)
                    .map(|j| ((s * 7 + j) % 9) as f32 / 4.0 - 1.0)
                    .collect();
                env.step(&a, &mut obs).unwrap();
                let g = env.sim().gains().to_array();
                for j in 0..7 {
                    let want = spec.gain_action(j, g0[j], g[j]) as f32;
                    assert_eq!(obs[d - 7 + j].to_bits(), want.to_bits(), "{name} {s} {j}");
                }
            }
        }
    }

    #[test]
    fn gain_mapping_hits_its_bounds() {
        let p = problem("feasible");
        let spec = EnvSpec::new(ActionKind::Gains, &p);
        let g0 = p.gains();
        assert_eq!(spec.gains_for(g0, &[0.0; 7]), g0);
        assert_eq!(spec.gains_for(g0, &[1.0; 7]).to_array(), spec.gain_high);
        assert_eq!(spec.gains_for(g0, &[-1.0; 7]).to_array(), spec.gain_low);
        assert_eq!(spec.gains_for(g0, &[5.0; 7]).to_array(), spec.gain_high);
        // Log scale: half the action is the geometric mean, and the inverse gives it back.
        let half = spec.gains_for(g0, &[0.5; 7]).to_array();
        for (i, (&h, &g)) in half.iter().zip(&g0.to_array()).enumerate() {
            let want = (g * spec.gain_high[i]).sqrt();
            assert!((h - want).abs() < 1e-12 * want, "{i}");
            let a = spec.gain_action(i, g, h);
            assert!((a - 0.5).abs() < 1e-12, "{i}: {a}");
            assert_eq!(spec.gain_high[i], g * GAIN_SPAN);
        }
        // A gain given as 0 (tune_benchmark's ki): linear on [0, 1], and back.
        let p0 = problem("tune_benchmark");
        let spec0 = EnvSpec::new(ActionKind::Gains, &p0);
        let g0 = p0.gains();
        assert_eq!(g0.to_array()[5], 0.0);
        assert_eq!(spec0.gains_for(g0, &[0.0; 7]), g0);
        let half = spec0.gains_for(g0, &[0.5; 7]).to_array();
        assert_eq!((spec0.gain_low[5], spec0.gain_high[5]), (0.0, 1.0));
        assert!((half[5] - 0.5).abs() < 1e-12);
        assert!((spec0.gain_action(5, 0.0, half[5]) - 0.5).abs() < 1e-12);
        assert_eq!(spec0.gain_action(5, 0.0, 0.0), 0.0);
        let mut bad = spec.clone();
        bad.gain_low[0] = 100.0;
        assert_eq!(bad.validate(&p).unwrap_err().arg, "gain_bounds");
    }

    #[test]
    fn zero_residual_is_the_controller_and_wheels_are_scaled() {
        let p = problem("feasible");
        let spec = Arc::new(EnvSpec::new(ActionKind::Residual, &p));
        let mut env = Env::new(p.clone(), spec, 0).unwrap();
        episode(&mut env, &[0.0, 0.0], 4);
        assert_eq!(env.metrics(), Sim::new(p.clone(), 4).run());

        let spec = Arc::new(EnvSpec::new(ActionKind::Wheels, &p));
        let mut env = Env::new(p.clone(), spec, 0).unwrap();
        let mut obs = vec![0.0; env.spec().obs_dim()];
        env.reset(1, &mut obs).unwrap();
        env.step(&[0.5, 0.5], &mut obs).unwrap();
        env.step(&[0.5, 0.5], &mut obs).unwrap();
        // Encoder speed / max is about 0.5 (motor lag 0.05 s makes it lower at first).
        assert!(obs[6] > 0.0 && obs[6] <= 0.5 + 1e-3, "{obs:?}");
        assert!(env.check_action(&[f32::NAN, 0.0]).is_err());
        assert_eq!(env.check_action(&[0.0]).unwrap_err().arg, "action");
    }

    #[test]
    fn collision_terminates_with_a_penalty() {
        let p = problem("obstacles");
        let spec = Arc::new(EnvSpec::new(ActionKind::Wheels, &p));
        let mut env = Env::new(p.clone(), spec, 0).unwrap();
        let (ret, steps, out) = episode(&mut env, &[1.0, 1.0], 0);
        assert!(out.terminated && !out.truncated);
        assert!(steps < p.n_ticks());
        assert!(ret < -10.0);
        assert!(env.metrics().collided);
    }

    #[test]
    fn skipped_ticks_are_never_a_credit() {
        // Without a baseline: the collision tick's cost for every tick left.
        assert_eq!(skipped_ticks_charge(0.5, 4, None), 2.0);
        // A baseline dearer than the collision tick (it fell behind, the policy crashed while
        // on the reference): charging c alone would pay the policy 3 x (5 - 1) for crashing;
        // net of the baseline each of those ticks costs 0, the cheaper one 2 - 0.5.
        let tail = [10.0, 15.0, 20.0, 25.0, 25.5];
        assert_eq!(skipped_ticks_charge(2.0, 4, Some(&tail)), 1.5);
        assert_eq!(skipped_ticks_charge(1.0, 4, Some(&tail)), 0.5);
        assert_eq!(skipped_ticks_charge(0.5, 4, Some(&tail)), 0.0);
    }

    #[test]
    fn crashing_never_beats_the_baseline_driving_on() {
        let p = problem("obstacles");
        let mut spec = EnvSpec::new(ActionKind::Wheels, &p);
        spec.baseline_reward = true;
        spec.decision_ticks = 3;
        let mut env = Env::new(p.clone(), Arc::new(spec.clone()), 0).unwrap();
        let (ret, _, out) = episode(&mut env, &[1.0, 1.0], 0);
        assert!(out.terminated);
        let m = env.metrics();
        assert!(m.ticks < p.n_ticks());
        // The ticks driven count against the baseline's same ticks, the skipped ones never in
        // the policy's favour: the return is at most the penalty plus what driving gained.
        let mut base = Sim::new(p.clone(), 0);
        let b_driven: f64 = (0..m.ticks)
            .map(|_| base.advance::<false>(Command::Controller).error.cost())
            .sum();
        let bound = -spec.collision_penalty + (b_driven - m.tracking_cost * m.ticks as f64);
        assert!(ret <= bound + 1e-9, "{ret} > {bound}");
    }

    #[test]
    fn observation_on_the_reference() {
        let p = problem("ideal");
        let spec = Arc::new(EnvSpec::new(ActionKind::Residual, &p));
        let mut env = Env::new(p.clone(), spec.clone(), 0).unwrap();
        let mut obs = vec![0.0; spec.obs_dim()];
        env.reset(0, &mut obs).unwrap();
        assert_eq!(obs.len(), 17);
        // At rest on the start of the path: no error, heading aligned, all time left.
        assert!(obs[0].abs() < 1e-6 && obs[1].abs() < 1e-6);
        assert!(obs[2].abs() < 1e-6 && (obs[3] - 1.0).abs() < 1e-6);
        assert_eq!(obs[14], 1.0);
        // Lookahead points lie ahead (x > 0) once the reference moves.
        for _ in 0..50 {
            env.step(&[0.0, 0.0], &mut obs).unwrap();
        }
        assert!(
            obs[8] > 0.0 && obs[10] > obs[8] && obs[12] > obs[10],
            "{obs:?}"
        );
        assert!((obs[14] - (1.0 - 50.0 / 501.0)).abs() < 1e-6);
        // The controller's command of the next tick, as the tick then gives it.
        let (ur, ul) = (obs[15], obs[16]);
        let umax = p.config().robot.max_wheel_speed;
        env.enable_log().unwrap();
        env.step(&[0.0, 0.0], &mut obs).unwrap();
        let rec = env.sim().log().unwrap()[0];
        assert_eq!(
            (ur, ul),
            ((rec.cmd.r / umax) as f32, (rec.cmd.l / umax) as f32)
        );
        assert!(ur > 0.0 && ul > 0.0);
    }

    #[test]
    fn replaying_the_history_rebuilds_the_env_bit_for_bit() {
        let p = problem("random_tracks");
        for kind in [ActionKind::Wheels, ActionKind::Gains] {
            let spec = Arc::new(EnvSpec::new(kind, &p));
            let n = spec.action_dim();
            let mut env = Env::new(p.clone(), spec.clone(), 0).unwrap();
            let mut obs = vec![0.0; spec.obs_dim()];
            env.reset(11, &mut obs).unwrap();
            env.reset_next(&mut obs).unwrap(); // a later episode of the sequence
            let act = |i: usize| -> Vec<f32> {
                (0..n)
                    .map(|j| ((i * 7 + j * 3) % 11) as f32 / 5.5 - 1.0)
                    .collect()
            };
            for i in 0..20 {
                env.step(&act(i), &mut obs).unwrap();
            }
            env.enable_log().unwrap();
            for i in 20..25 {
                env.step(&act(i), &mut obs).unwrap();
            }
            let h = env.history();
            assert_eq!((h.actions.len(), h.log_from), (25 * n, Some(20)));
            let mut copy = Env::new(p.clone(), spec.clone(), 0).unwrap();
            let mut obs2 = vec![0.0; spec.obs_dim()];
            copy.replay(&h, &mut obs2).unwrap();
            assert_eq!(obs, obs2);
            assert_eq!(copy.history(), h);
            assert_eq!(copy.sim().log().unwrap(), env.sim().log().unwrap());
            for i in 25..60 {
                let (a, b) = (env.step(&act(i), &mut obs), copy.step(&act(i), &mut obs2));
                assert_eq!(a, b);
                assert_eq!(obs, obs2);
                if a.is_err() || env.is_over() {
                    break;
                }
            }
            assert_eq!(env.metrics(), copy.metrics());
            // A history that cannot be replayed is refused, naming it.
            let bad = EnvHistory {
                actions: vec![0.0; n + 1],
                ..h.clone()
            };
            assert_eq!(copy.replay(&bad, &mut obs2).unwrap_err().arg, "history");
        }
    }
}

//! Many environments stepped together, and whole-episode Monte-Carlo rollouts.
//!
//! [`Batch`] holds `N` [`Env`]s and steps them in one call, writing observations, rewards
//! and flags into caller-owned buffers (no allocation per step), split over the cores when
//! the work of the call pays for the hand-off (`N` x ticks per step x the measured cost of a
//! tick, at least [`PARALLEL_MIN_NS`]). It reuses the single
//! environment's action mapping, observation and reward: there is no second copy.
//!
//! [`rollout`] runs whole episodes for every (row, seed) pair with the problem's controller
//! and returns their metrics: the engine of tuning. A row is a row of the law's knobs
//! ([`Rows::knobs`]: the geometric law's gains, MPC's weights), run as one batch whatever the
//! law.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use rayon::prelude::*;

use crate::config::Gains;
use crate::control::KnobSetting;
use crate::error::ConfigError;
use crate::limits::{MAX_BATCH_BYTES, MAX_ROLLOUT_EPISODES, MAX_STEP_TICKS};
use crate::metrics::EpisodeMetrics;
use crate::problem::Problem;
use crate::rl::env::{Env, EnvError, EnvHistory, EnvSpec};
use crate::rl::pool;
use crate::sim::check_episode;
use crate::sim::{Command, Sim};

/// Most environments in one batch.
pub const MAX_ENVS: usize = 1 << 20;
/// Work of one call (in nanoseconds of ticks on one core) from which it is split over the
/// threads: the hand-off (`rl::pool`: publishing the call, a helper joining, the
/// last part's wait) costs a few microseconds when the helpers are awake and more when they
/// sleep (measured from Python: 64 wheel environments, about 10 us of ticks, ran 8% slower
/// split than on the calling thread; 16 gain environments, 25 us, 1.5x faster).
pub const PARALLEL_MIN_NS: f64 = 20_000.0;
/// [`PARALLEL_MIN_NS`] of a reset, which goes to rayon's pool (rare calls: a hand-off of
/// tens of microseconds).
const RESET_PARALLEL_MIN_NS: f64 = 40_000.0;
/// Parts per thread of a parallel call (several, so that a slow or late thread does not hold
/// the rest; each thread keeps its own parts from call to call when it keeps pace).
const PARTS_PER_THREAD: usize = 8;
/// Most parts of a parallel step.
const MAX_PARTS: usize = 64;
/// Environments per parallel work item of a reset or replay.
const CHUNK: usize = 64;
/// The first guess of a tick's cost (ns) before a step measured it.
const FIRST_TICK_NS: f64 = 200.0;
/// A reset's cost beyond its ticks, in ticks (a randomized reset draws and plans a task).
const RESET_TICKS: f64 = 20.0;
const RANDOMIZED_RESET_TICKS: f64 = 1000.0;

/// Whether a call runs on the thread pool.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Parallel {
    /// When its work pays for the hand-off ([`PARALLEL_MIN_NS`], from the measured cost of
    /// a tick): the default.
    #[default]
    Auto,
    Never,
    Always,
}

/// What one batch step ended: how many episodes ended in it, and how many
/// sub-environments it reset. Both 0 on most steps, where the caller has nothing to add.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StepCounts {
    pub ended: usize,
    pub reset: usize,
}

/// What happens when a sub-environment's episode ends (Gymnasium's `AutoresetMode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Autoreset {
    /// The step after the end resets it (its action is ignored, reward 0, flags false).
    NextStep,
    /// It is reset within the same step; the final observation and metrics are kept apart.
    SameStep,
    /// Never reset automatically; stepping it again is an error.
    Disabled,
}

/// Caller-owned output buffers of one batch step (`N` = number of environments).
pub struct StepBuffers<'a> {
    /// `N * obs_dim` observations.
    pub obs: &'a mut [f32],
    pub rewards: &'a mut [f64],
    pub terminated: &'a mut [bool],
    pub truncated: &'a mut [bool],
    /// `N * obs_dim`: the last observation of each episode that ended this step (SameStep).
    pub final_obs: &'a mut [f32],
    /// `N * METRICS_ROW`: metrics of each episode that ended this step ([`metrics_row`]), else NaN.
    pub final_metrics: &'a mut [f64],
    /// Whether the sub-environment was reset by this step (NextStep) or within it (SameStep).
    pub reset: &'a mut [bool],
}

/// Output buffers a batch step writes into, owned: for Rust callers and tests (Python passes
/// its own numpy arrays).
#[derive(Debug, Clone, PartialEq)]
pub struct OwnedStepBuffers {
    pub obs: Vec<f32>,
    pub rewards: Vec<f64>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    pub final_obs: Vec<f32>,
    pub final_metrics: Vec<f64>,
    pub reset: Vec<bool>,
}

impl OwnedStepBuffers {
    /// Buffers for `n` environments of `obs_dim` observations.
    pub fn new(n: usize, obs_dim: usize) -> Self {
        Self {
            obs: vec![0.0; n * obs_dim],
            rewards: vec![0.0; n],
            terminated: vec![false; n],
            truncated: vec![false; n],
            final_obs: vec![0.0; n * obs_dim],
            final_metrics: vec![0.0; n * METRICS_ROW],
            reset: vec![false; n],
        }
    }

    /// The buffers as a step takes them.
    pub fn view(&mut self) -> StepBuffers<'_> {
        StepBuffers {
            obs: &mut self.obs,
            rewards: &mut self.rewards,
            terminated: &mut self.terminated,
            truncated: &mut self.truncated,
            final_obs: &mut self.final_obs,
            final_metrics: &mut self.final_metrics,
            reset: &mut self.reset,
        }
    }
}

/// Columns of a metrics row: the six of [`crate::metrics::METRIC_NAMES`], then `ticks` and
/// `mpc_fallbacks`.
pub const METRICS_ROW: usize = 8;

/// One episode's metrics as a row of [`METRICS_ROW`] numbers.
pub fn metrics_row(m: &EpisodeMetrics) -> [f64; METRICS_ROW] {
    let v = m.values();
    [
        v[0],
        v[1],
        v[2],
        v[3],
        v[4],
        v[5],
        m.ticks as f64,
        m.fallbacks as f64,
    ]
}

/// Tasks a randomized problem draws to estimate a batch's memory ([`Batch::new`]).
const MEMORY_DRAWS: u64 = 8;

/// `N` environments of one problem and one spec.
#[derive(Debug, Clone)]
pub struct Batch {
    envs: Vec<Env>,
    /// Sub-environments whose episode has ended and that NextStep resets at the next step.
    pending: Vec<bool>,
    spec: Arc<EnvSpec>,
    /// The actions of every step since step `first`, `N * action_dim` each (one contiguous
    /// copy per step; the environments keep none): what [`Batch::history`] needs.
    actions: Vec<f32>,
    first: u64,
    /// Steps taken so far.
    now: u64,
    /// The step of each sub-environment's first action in its current episode.
    start: Vec<u64>,
    /// The measured cost of one tick of one environment (ns), an average over the last calls:
    /// what decides whether a call is split over the threads.
    tick_ns: f64,
    parallel: Parallel,
    /// Whether the last row of `actions` is the next step's, staged ([`Batch::stage`]).
    staged: bool,
}

/// A vector of `n` copies of `value`, or an error naming `arg` instead of an abort when the
/// memory is not there.
pub(crate) fn try_vec<T: Clone>(arg: &str, n: usize, value: T) -> Result<Vec<T>, EnvError> {
    let mut v = Vec::new();
    v.try_reserve_exact(n).map_err(|_| {
        EnvError::new(
            arg,
            format!(
                "cannot allocate {n} x {} bytes",
                std::mem::size_of::<T>().max(1)
            ),
        )
    })?;
    v.resize(n, value);
    Ok(v)
}

impl Batch {
    /// `n` environments; refused (before anything is allocated) beyond [`MAX_ENVS`], beyond
    /// [`MAX_STEP_TICKS`] ticks per step or [`MAX_BATCH_BYTES`] of memory.
    pub fn new(problem: Arc<Problem>, spec: Arc<EnvSpec>, n: usize) -> Result<Self, EnvError> {
        if n == 0 || n > MAX_ENVS {
            return Err(EnvError::new(
                "num_envs",
                format!("must be in [1, {MAX_ENVS}], got {n}"),
            ));
        }
        // A step runs its ticks, and with `baseline_reward` a reset also runs the baseline's
        // whole episode.
        let ticks = spec.decision_ticks.min(problem.n_ticks())
            + if spec.baseline_reward {
                problem.n_ticks()
            } else {
                0
            };
        if ticks.saturating_mul(n) > MAX_STEP_TICKS {
            return Err(EnvError::new(
                "num_envs",
                format!(
                    "{n} environments x {ticks} ticks per step{} is more than a step may run \
                     ({MAX_STEP_TICKS} ticks); lower num_envs or decision_ticks",
                    if spec.baseline_reward {
                        " (with baseline_reward, a reset runs a whole episode)"
                    } else {
                        ""
                    }
                ),
            ));
        }
        // Each environment of a randomized problem holds its own episode's reference, whose
        // length varies from task to task: the mean of a few drawn tasks, doubled (tasks
        // longer than the mean, the allocator's rounding). The action record keeps every step
        // since the oldest running episode began, trimmed once that is half of it, in a
        // vector that grows by doubling: up to 4 of the longest episode's steps of actions.
        let (ref_bytes, longest) = if problem.is_randomized() {
            let sample = std::mem::size_of_val(&problem.reference().samples()[0]);
            let (mut samples, mut longest, mut drawn) = (0, 0, 0);
            // A task that cannot be drawn is an error at the reset that draws it, not here.
            for e in (0..MEMORY_DRAWS).filter_map(|seed| problem.try_episode(seed).ok()) {
                samples += e.reference().samples().len();
                longest = longest.max(e.n_ticks());
                drawn += 1;
            }
            if drawn == 0 {
                (samples, longest, drawn) =
                    (problem.reference().samples().len(), problem.n_ticks(), 1);
            }
            let mean = samples.div_ceil(drawn);
            (2 * mean * sample + std::mem::size_of::<Problem>(), longest)
        } else {
            (0, problem.n_ticks())
        };
        let steps = longest.div_ceil(spec.decision_ticks.max(1)) + 1;
        let per_env = std::mem::size_of::<Env>()
            + 2 * spec.obs_dim() * std::mem::size_of::<f32>()
            + 64
            + if spec.baseline_reward {
                (problem.n_ticks() + 1) * std::mem::size_of::<f64>()
            } else {
                0
            }
            + ref_bytes
            + 4 * steps * spec.action_dim() * std::mem::size_of::<f32>();
        if per_env.saturating_mul(n) > MAX_BATCH_BYTES {
            return Err(EnvError::new(
                "num_envs",
                format!(
                    "{n} environments of about {per_env} bytes each are more than a batch may \
                     take ({MAX_BATCH_BYTES} bytes)"
                ),
            ));
        }
        let mut first = Env::new(problem, spec.clone(), 0)?;
        first.set_recording(false);
        Ok(Self {
            envs: try_vec("num_envs", n, first)?,
            pending: try_vec("num_envs", n, false)?,
            spec,
            actions: Vec::new(),
            first: 0,
            now: 0,
            start: try_vec("num_envs", n, 0)?,
            tick_ns: FIRST_TICK_NS,
            parallel: Parallel::Auto,
            staged: false,
        })
    }

    /// Choose when calls run on the thread pool ([`Parallel::Auto`] by default); the results
    /// are the same bit for bit either way.
    pub fn set_parallel(&mut self, parallel: Parallel) {
        self.parallel = parallel;
    }

    /// Whether a call of `ticks` ticks per environment over `n` of them pays for the pool.
    fn parallel_pays(&self, n: usize, ticks: f64, min_ns: f64) -> bool {
        match self.parallel {
            Parallel::Never => false,
            Parallel::Always => true,
            Parallel::Auto => {
                n > 1
                    && rayon::current_num_threads() > 1
                    && n as f64 * ticks * self.tick_ns >= min_ns
            }
        }
    }

    /// Fold a call's measured work (`ns` of one thread's time for `ticks` ticks) into the
    /// estimate of a tick's cost; a call that was descheduled or found the cache cold moves
    /// it by a bounded factor only.
    fn measured(&mut self, ns: f64, ticks: usize) {
        let t = ns / ticks.max(1) as f64;
        if t.is_finite() && t > 0.0 {
            let t = t.clamp(self.tick_ns / 4.0, self.tick_ns * 4.0);
            self.tick_ns = (0.75 * self.tick_ns + 0.25 * t).clamp(1.0, 1e9);
        }
    }

    /// Ticks of work per environment of a reset.
    fn reset_ticks(&self) -> f64 {
        let problem = self.envs[0].sim().base_problem();
        let mut t = if problem.is_randomized() {
            RANDOMIZED_RESET_TICKS
        } else {
            RESET_TICKS
        };
        if self.spec.baseline_reward {
            t += problem.n_ticks() as f64;
        }
        t
    }

    pub fn len(&self) -> usize {
        self.envs.len()
    }
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }
    pub fn spec(&self) -> &Arc<EnvSpec> {
        &self.spec
    }
    pub fn envs(&self) -> &[Env] {
        &self.envs
    }
    /// Which sub-environments NextStep resets at the next step.
    pub fn pending(&self) -> &[bool] {
        &self.pending
    }

    /// Each sub-environment's [`EnvHistory`]: what [`Batch::replay`] needs.
    pub fn history(&self) -> Vec<EnvHistory> {
        let a = self.spec.action_dim();
        let row = self.envs.len() * a;
        self.envs
            .iter()
            .enumerate()
            .map(|(i, env)| {
                let mut h = env.history();
                let from = (self.start[i] - self.first) as usize;
                let to = (self.now - self.first) as usize;
                h.actions = (from..to)
                    .flat_map(|s| &self.actions[s * row + i * a..s * row + (i + 1) * a])
                    .copied()
                    .collect();
                h
            })
            .collect()
    }

    /// Rebuild every sub-environment from its [`EnvHistory`] (in parallel) and the
    /// pending-reset flags: the batch exactly as it was (see [`Env::replay`]).
    pub fn replay(&mut self, histories: &[EnvHistory], pending: &[bool]) -> Result<(), EnvError> {
        let n = self.envs.len();
        if histories.len() != n || pending.len() != n {
            return Err(EnvError::new(
                "history",
                format!("expected {n} sub-environments, got {}", histories.len()),
            ));
        }
        let (d, a) = (self.spec.obs_dim(), self.spec.action_dim());
        self.envs
            .par_iter_mut()
            .zip(histories.par_iter())
            .with_min_len(CHUNK)
            .try_for_each_init(|| vec![0.0; d], |obs, (env, h)| env.replay(h, obs))?;
        self.pending.copy_from_slice(pending);
        // The action record: each history ends at the current step.
        let steps = histories
            .iter()
            .map(|h| h.actions.len() / a)
            .max()
            .unwrap_or(0);
        self.actions = vec![0.0; steps * n * a];
        (self.first, self.now) = (0, steps as u64);
        self.staged = false;
        for (i, h) in histories.iter().enumerate() {
            let len = h.actions.len() / a;
            self.start[i] = (steps - len) as u64;
            for (s, act) in h.actions.chunks_exact(a).enumerate() {
                let at = (steps - len + s) * n * a + i * a;
                self.actions[at..at + a].copy_from_slice(act);
            }
        }
        Ok(())
    }

    /// Close the record of one step (its actions are already in it): sub-environments reset
    /// by it start their episode at the next step. Drops the steps no current episode needs
    /// any more (amortized O(1), and no allocation once the record has reached its size).
    fn record(&mut self, row: usize, reset: &[bool]) {
        self.now += 1;
        for (s, &r) in self.start.iter_mut().zip(reset) {
            if r {
                *s = self.now;
            }
        }
        if self.now.is_multiple_of(64) {
            let oldest = self.start.iter().copied().min().unwrap_or(self.now);
            if (oldest - self.first) * 2 >= self.now - self.first {
                self.actions.drain(..(oldest - self.first) as usize * row);
                self.first = oldest;
            }
        }
    }

    /// Reset the environments where `mask` is true (all if `None`): with `seeds[i]` where
    /// given, else the next seed of their sequence. Writes their observations. An error names
    /// a sub-environment whose randomized task could not be drawn (the others are reset).
    pub fn reset(
        &mut self,
        seeds: Option<&[u64]>,
        mask: Option<&[bool]>,
        obs: &mut [f32],
    ) -> Result<(), EnvError> {
        self.reset_cancellable(seeds, mask, obs, &AtomicBool::new(false))
    }

    /// [`Batch::reset`] that stops early (with an error) once `cancel` is set.
    pub fn reset_cancellable(
        &mut self,
        seeds: Option<&[u64]>,
        mask: Option<&[bool]>,
        obs: &mut [f32],
        cancel: &AtomicBool,
    ) -> Result<(), EnvError> {
        let d = self.spec.obs_dim();
        for (i, s) in self.start.iter_mut().enumerate() {
            if mask.is_none_or(|m| m[i]) {
                *s = self.now;
            }
        }
        let one = |i: usize, env: &mut Env, pending: &mut bool, o: &mut [f32]| {
            if mask.is_some_and(|m| !m[i]) {
                return Ok(());
            }
            if cancel.load(Ordering::Relaxed) {
                return Err(EnvError::new("reset", "interrupted"));
            }
            *pending = false;
            match seeds {
                Some(s) => env.reset(s[i], o),
                None => env.reset_next(o),
            }
            .map_err(|e| sub_env_error(i, e))
        };
        if self.parallel_pays(self.envs.len(), self.reset_ticks(), RESET_PARALLEL_MIN_NS) {
            (
                self.envs.par_iter_mut(),
                self.pending.par_iter_mut(),
                obs.par_chunks_mut(d),
            )
                .into_par_iter()
                .enumerate()
                .with_min_len(CHUNK)
                .try_for_each(|(i, (env, pending, o))| one(i, env, pending, o))
        } else {
            for (i, ((env, pending), o)) in self
                .envs
                .iter_mut()
                .zip(self.pending.iter_mut())
                .zip(obs.chunks_mut(d))
                .enumerate()
            {
                one(i, env, pending, o)?;
            }
            Ok(())
        }
    }

    /// Check a batch of actions (`N * action_dim`): shape and finiteness.
    pub fn check_actions(&self, actions: &[f32]) -> Result<(), EnvError> {
        let (n, a) = (self.envs.len(), self.spec.action_dim());
        if actions.len() != n * a {
            return Err(EnvError::new(
                "actions",
                format!("expected shape ({n}, {a}), got {} numbers", actions.len()),
            ));
        }
        if let Some(i) = actions.iter().position(|v| !v.is_finite()) {
            return Err(EnvError::new(
                "actions",
                format!("must be finite, got {} at row {}", actions[i], i / a),
            ));
        }
        Ok(())
    }

    /// Step every environment (actions already checked with [`Batch::check_actions`]); on
    /// the calling thread or split over the pool, whichever the work per call pays for.
    pub fn step(
        &mut self,
        actions: &[f32],
        mode: Autoreset,
        out: StepBuffers<'_>,
    ) -> Result<StepCounts, EnvError> {
        self.stage(actions)?;
        self.step_staged(mode, out)
    }

    /// Copy the next step's actions (`N * action_dim`, checked) into the batch's record, where
    /// [`Batch::step_staged`] reads them: the one copy a step makes of its actions (a binding
    /// makes it while it still holds the caller's array, then lets go of it). The record
    /// grows with the steps: memory that is not there is an error naming `num_envs`, not an
    /// abort.
    pub fn stage(&mut self, actions: &[f32]) -> Result<(), EnvError> {
        let row = self.envs.len() * self.spec.action_dim();
        assert_eq!(actions.len(), row, "stage: actions of the wrong length");
        if self.staged {
            let at = self.actions.len() - row;
            self.actions[at..].copy_from_slice(actions);
        } else {
            self.actions.try_reserve(row).map_err(|_| {
                EnvError::new(
                    "num_envs",
                    format!(
                        "cannot allocate memory for the record of the actions ({} bytes a \
                         step, kept since the oldest running episode began): fewer \
                         environments",
                        row * std::mem::size_of::<f32>()
                    ),
                )
            })?;
            self.actions.extend_from_slice(actions);
            self.staged = true;
        }
        Ok(())
    }

    /// [`Batch::step`] with the actions of the last [`Batch::stage`].
    pub fn step_staged(
        &mut self,
        mode: Autoreset,
        out: StepBuffers<'_>,
    ) -> Result<StepCounts, EnvError> {
        assert!(self.staged, "step_staged: no staged actions");
        let d = self.spec.obs_dim();
        let a = self.spec.action_dim();
        let row0 = self.actions.len() - self.envs.len() * a;
        if mode == Autoreset::Disabled {
            if let Some(i) = self.envs.iter().position(Env::is_over) {
                self.actions.truncate(row0);
                self.staged = false;
                return Err(EnvError::new(
                    "step",
                    format!("sub-environment {i} is over; reset it first (autoreset disabled)"),
                ));
            }
        }
        let StepBuffers {
            obs,
            rewards,
            terminated,
            truncated,
            final_obs,
            final_metrics,
            reset,
        } = out;
        let n = self.envs.len();
        let ticks = self
            .spec
            .decision_ticks
            .min(self.envs[0].sim().problem().n_ticks());
        let threads = rayon::current_num_threads();
        let parallel = self.parallel_pays(n, ticks as f64, PARALLEL_MIN_NS);
        self.staged = false;
        let actions = &self.actions[row0..];
        if parallel {
            let parts = (threads * PARTS_PER_THREAD).min(n).min(MAX_PARTS);
            let size = n.div_ceil(parts);
            // The parts' rows, each taken by the thread that runs it (on the stack: no
            // allocation per call).
            let mut slots: [Option<Part<'_>>; MAX_PARTS] = std::array::from_fn(|_| None);
            let rows = self
                .envs
                .chunks_mut(size)
                .zip(self.pending.chunks_mut(size))
                .zip(actions.chunks(size * a))
                .zip(obs.chunks_mut(size * d))
                .zip(rewards.chunks_mut(size))
                .zip(terminated.chunks_mut(size))
                .zip(truncated.chunks_mut(size))
                .zip(final_obs.chunks_mut(size * d))
                .zip(final_metrics.chunks_mut(size * METRICS_ROW))
                .zip(reset.chunks_mut(size));
            let mut used = 0;
            for (slot, (((((((((envs, pending), act), o), r), te), tr), fo), fm), rs)) in
                slots.iter_mut().zip(rows)
            {
                *slot = Some(Part {
                    envs,
                    pending,
                    actions: act,
                    out: StepBuffers {
                        obs: o,
                        rewards: r,
                        terminated: te,
                        truncated: tr,
                        final_obs: fo,
                        final_metrics: fm,
                        reset: rs,
                    },
                });
                used += 1;
            }
            let failed: Mutex<Option<(usize, EnvError)>> = Mutex::new(None);
            // The parts' own time, without the hand-off: what the work costs on one thread.
            let busy = AtomicU64::new(0);
            pool::for_each_mut(threads, &mut slots[..used], |p, slot| {
                let Some(part) = slot.take() else { return };
                let t0 = Instant::now();
                // Errors are rare (an autoreset whose task cannot be drawn): keep the first.
                let res = step_part(part.envs, part.pending, part.actions, mode, part.out);
                busy.fetch_add(t0.elapsed().as_nanos() as u64, Ordering::Relaxed);
                if let Err((i, e)) = res {
                    let i = p * size + i;
                    let mut first = failed.lock().unwrap_or_else(|p| p.into_inner());
                    if first.as_ref().is_none_or(|(j, _)| i < *j) {
                        *first = Some((i, e));
                    }
                }
            });
            if let Some((i, e)) = failed.into_inner().unwrap_or_else(|p| p.into_inner()) {
                self.actions.truncate(row0);
                return Err(sub_env_error(i, e));
            }
            self.measured(busy.into_inner() as f64, n * ticks);
        } else {
            let t0 = Instant::now();
            let all = StepBuffers {
                obs,
                rewards: &mut *rewards,
                terminated: &mut *terminated,
                truncated: &mut *truncated,
                final_obs,
                final_metrics,
                reset: &mut *reset,
            };
            if let Err((i, e)) = step_part(&mut self.envs, &mut self.pending, actions, mode, all) {
                self.actions.truncate(row0);
                return Err(sub_env_error(i, e));
            }
            self.measured(t0.elapsed().as_nanos() as f64, n * ticks);
        }
        self.record(n * a, reset);
        let ended = terminated
            .iter()
            .zip(truncated.iter())
            .filter(|(&te, &tr)| te | tr)
            .count();
        let reset = reset.iter().filter(|&&r| r).count();
        Ok(StepCounts { ended, reset })
    }
}

/// The rows of one part of a parallel step.
struct Part<'a> {
    envs: &'a mut [Env],
    pending: &'a mut [bool],
    actions: &'a [f32],
    out: StepBuffers<'a>,
}

/// Step the environments of one contiguous part (`out` holds their rows); an error names the
/// part's row that failed.
fn step_part(
    envs: &mut [Env],
    pending: &mut [bool],
    actions: &[f32],
    mode: Autoreset,
    out: StepBuffers<'_>,
) -> Result<(), (usize, EnvError)> {
    let a = actions.len() / envs.len();
    let d = out.obs.len() / envs.len();
    let rows = envs
        .iter_mut()
        .zip(pending.iter_mut())
        .zip(actions.chunks_exact(a))
        .zip(out.obs.chunks_exact_mut(d))
        .zip(out.final_obs.chunks_exact_mut(d))
        .zip(out.final_metrics.chunks_exact_mut(METRICS_ROW))
        .zip(out.rewards.iter_mut())
        .zip(out.terminated.iter_mut())
        .zip(out.truncated.iter_mut())
        .zip(out.reset.iter_mut());
    for (i, (((((((((env, p), act), o), fo), fm), r), te), tr), rs)) in rows.enumerate() {
        step_one(env, p, act, mode, o, r, te, tr, fo, fm, rs).map_err(|e| (i, e))?;
    }
    Ok(())
}

/// `e` of sub-environment `i`.
fn sub_env_error(i: usize, e: EnvError) -> EnvError {
    EnvError::new(e.arg, format!("{} (sub-environment {i})", e.message))
}

/// One sub-environment's step with autoreset.
#[allow(clippy::too_many_arguments)]
#[inline]
fn step_one(
    env: &mut Env,
    pending: &mut bool,
    action: &[f32],
    mode: Autoreset,
    obs: &mut [f32],
    reward: &mut f64,
    terminated: &mut bool,
    truncated: &mut bool,
    final_obs: &mut [f32],
    final_metrics: &mut [f64],
    reset: &mut bool,
) -> Result<(), EnvError> {
    final_metrics.fill(f64::NAN);
    if mode == Autoreset::NextStep && *pending {
        *pending = false;
        *reward = 0.0;
        *terminated = false;
        *truncated = false;
        *reset = true;
        return env.reset_next(obs);
    }
    *reset = false;
    let out = env.step_unchecked(action, obs);
    *reward = out.reward;
    *terminated = out.terminated;
    *truncated = out.truncated;
    if out.terminated || out.truncated {
        final_metrics.copy_from_slice(&metrics_row(&env.metrics()));
        match mode {
            Autoreset::NextStep => *pending = true,
            Autoreset::SameStep => {
                final_obs.copy_from_slice(obs);
                *reset = true;
                env.reset_next(obs)?;
            }
            Autoreset::Disabled => {}
        }
    }
    Ok(())
}

/// Ticks between two looks at the cancel flag inside an episode (a few hundred microseconds).
const CANCEL_EVERY: usize = 4096;

/// Why a rollout stopped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RolloutError {
    /// The sizes or the work were refused before anything ran.
    #[error("{0}")]
    Refused(EnvError),
    /// An episode could not run or did not stay finite.
    #[error("{0}")]
    Episode(EnvError),
    /// The cancel flag was set.
    #[error("interrupted")]
    Cancelled,
}

/// Check the size of a rollout of `rows` rows (named `arg`) by `seeds` seeds before anything
/// runs.
pub fn check_rollout(arg: &str, rows: usize, seeds: usize) -> Result<(), EnvError> {
    let episodes = rows.saturating_mul(seeds);
    if episodes > MAX_ROLLOUT_EPISODES {
        return Err(EnvError::new(
            arg,
            format!(
                "{rows} rows x {seeds} seeds = {episodes} episodes, more than one rollout may \
                 run ({MAX_ROLLOUT_EPISODES}); split it"
            ),
        ));
    }
    Ok(())
}

/// The rows of a rollout: what the episodes of each row run. Built from rows of the problem's
/// law's knobs ([`Rows::knobs`], whatever the law), of gains ([`Rows::gains`]) or the problem
/// as it is ([`Rows::own`]).
#[derive(Debug, Clone)]
pub struct Rows {
    /// The problem as given: the simulations of gain rows run it.
    problem: Arc<Problem>,
    rows: Vec<Row>,
    /// The argument the rows came in (errors name `arg[m]`).
    arg: String,
}

#[derive(Debug, Clone)]
enum Row {
    /// The problem's own episodes with these gains (set on its simulations, nothing rebuilt:
    /// the geometric law's knobs; with another law, its fallback's gains).
    Gains(Gains),
    /// Another problem (the given one with other knobs of a law that keeps them in itself,
    /// such as MPC's weights), built once and shared by the row's episodes, with its gains.
    Problem(Arc<Problem>),
}

impl Rows {
    /// One row: `problem` as it is.
    pub fn own(problem: &Arc<Problem>) -> Self {
        Self {
            problem: problem.clone(),
            rows: vec![Row::Gains(problem.gains())],
            arg: "knobs".into(),
        }
    }

    /// Rows of the geometric law's gains on `problem`, whatever its law (with MPC, the gains
    /// of its fallback), validated; errors name `arg[m]`.
    pub fn gains(problem: &Arc<Problem>, gains: &[Gains], arg: &str) -> Result<Self, ConfigError> {
        for (m, g) in gains.iter().enumerate() {
            g.validate(&format!("{arg}[{m}]"))?;
        }
        Ok(Self {
            problem: problem.clone(),
            rows: gains.iter().copied().map(Row::Gains).collect(),
            arg: arg.into(),
        })
    }

    /// `m` rows of the problem's knobs ([`Problem::knobs`]: the law's, the geometric law's seven
    /// gains or MPC's weights, and with `filter` the filter's process noise after them),
    /// `width` values each, row after row in `values`; validated, errors name `arg[m]`. Rows
    /// of gains run on the problem's own simulations (the fast path); knobs that live in the
    /// problem's configuration (MPC's, the filter's) get a problem a row.
    pub fn knobs(
        problem: &Arc<Problem>,
        values: &[f64],
        m: usize,
        width: usize,
        arg: &str,
        filter: bool,
    ) -> Result<Self, ConfigError> {
        if m.checked_mul(width) != Some(values.len()) {
            return Err(ConfigError::new(
                arg,
                format!("expected {m} rows of {width} values, got {}", values.len()),
            ));
        }
        let mut rows = Vec::new();
        rows.try_reserve_exact(m)
            .map_err(|_| ConfigError::new(arg, format!("cannot allocate {m} rows")))?;
        for i in 0..m {
            let row = &values[i * width..(i + 1) * width];
            rows.push(
                match problem.apply_knobs(row, &format!("{arg}[{i}]"), filter)? {
                    KnobSetting::Gains(g) => Row::Gains(g),
                    KnobSetting::Config(c) => {
                        if i == 0 {
                            check_row_problems(problem, m, arg)?;
                        }
                        Row::Problem(Arc::new(problem.with_knob_config(*c)))
                    }
                },
            );
        }
        Ok(Self {
            problem: problem.clone(),
            rows,
            arg: arg.into(),
        })
    }

    /// How many rows.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// The argument the rows came in (errors name `arg[m]`).
    pub fn arg(&self) -> &str {
        &self.arg
    }

    /// The problem the rows were built from.
    pub fn problem(&self) -> &Arc<Problem> {
        &self.problem
    }

    /// The problem row `m`'s episodes run and their gains.
    #[inline]
    fn row(&self, m: usize) -> (&Arc<Problem>, Gains) {
        match &self.rows[m] {
            Row::Gains(g) => (&self.problem, *g),
            Row::Problem(p) => (p, p.gains()),
        }
    }
}

/// Refuse `m` copies of `problem` (one a row) beyond [`MAX_BATCH_BYTES`].
fn check_row_problems(problem: &Problem, m: usize, arg: &str) -> Result<(), ConfigError> {
    let each = problem.approx_bytes();
    if each.saturating_mul(m) > MAX_BATCH_BYTES {
        return Err(ConfigError::new(
            arg,
            format!(
                "{m} rows of a problem of about {each} bytes each (a problem a row: the law keeps \
                 its knobs in itself) are more than a rollout may take ({MAX_BATCH_BYTES} \
                 bytes); split it"
            ),
        ));
    }
    Ok(())
}

/// Whole episodes for every row and every seed: `out[m * seeds.len() + r]` is the metrics of
/// row `m` with seed `r`. Runs in parallel on the rayon pool; no allocation per tick.
///
/// # Panics
/// If `out` does not have `rows.len() * seeds.len()` slots or an episode fails (see
/// [`rollout_cancellable`], which returns those as errors).
pub fn rollout(rows: &Rows, seeds: &[u64], out: &mut [EpisodeMetrics]) {
    assert_eq!(
        out.len(),
        rows.len() * seeds.len(),
        "rollout: output length"
    );
    if let Err(e) = rollout_cancellable(rows, seeds, out, &AtomicBool::new(false)) {
        panic!("rollout: {e}");
    }
}

/// [`rollout`] that checks its sizes ([`check_rollout`]), reports an episode whose randomized
/// task cannot be drawn or whose metrics are not finite, and stops within a few hundred
/// microseconds of `cancel` being set.
pub fn rollout_cancellable(
    rows: &Rows,
    seeds: &[u64],
    out: &mut [EpisodeMetrics],
    cancel: &AtomicBool,
) -> Result<(), RolloutError> {
    let r = seeds.len();
    let arg = rows.arg.as_str();
    check_rollout(arg, rows.len(), r).map_err(RolloutError::Refused)?;
    if out.len() != rows.len() * r {
        return Err(RolloutError::Refused(EnvError::new(
            "out",
            format!("expected {} slots, got {}", rows.len() * r, out.len()),
        )));
    }
    if r == 0 {
        return Ok(());
    }
    // Chunks of up to 16 episodes share one Sim (reset, not rebuilt, while its row's problem
    // stays the same: always for gain rows).
    let size = r.clamp(1, 16);
    out.par_chunks_mut(size).enumerate().try_for_each_init(
        || None::<Sim>,
        |sim, (c, chunk)| {
            let start = c * size;
            for (j, slot) in chunk.iter_mut().enumerate() {
                let idx = start + j;
                let (m, s) = (idx / r, idx % r);
                if cancel.load(Ordering::Relaxed) {
                    return Err(RolloutError::Cancelled);
                }
                let (problem, gains) = rows.row(m);
                let sim = match sim {
                    Some(sim) if Arc::ptr_eq(sim.base_problem(), problem) => {
                        sim.reset(seeds[s]);
                        sim
                    }
                    // A new Sim is reset to its seed.
                    _ => sim.insert(Sim::new(problem.clone(), seeds[s])),
                };
                check_episode(sim).map_err(|e| {
                    RolloutError::Episode(EnvError::new(
                        e.field,
                        format!("{} (seeds[{s}] = {})", e.message, seeds[s]),
                    ))
                })?;
                // The rows' gains were validated when they were built.
                sim.set_valid_gains(gains);
                // Sim::run, in slices, looking at the cancel flag between them.
                while !sim.done() {
                    for _ in 0..CANCEL_EVERY {
                        if sim.done() {
                            break;
                        }
                        sim.advance::<false>(Command::Controller);
                    }
                    if cancel.load(Ordering::Relaxed) {
                        return Err(RolloutError::Cancelled);
                    }
                }
                *slot = sim.metrics();
                if !slot.values().iter().all(|v| v.is_finite()) {
                    return Err(RolloutError::Episode(EnvError::new(
                        arg,
                        format!(
                            "the episode of {arg}[{m}] with seeds[{s}] = {} diverged: {:?}",
                            seeds[s], slot
                        ),
                    )));
                }
            }
            Ok(())
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::env::tests::problem;
    use crate::rl::env::ActionKind;

    type Bufs = OwnedStepBuffers;

    /// Sub-env i of a batch reset with seed s equals a single env reset with s + i, through
    /// autoresets, serial and parallel.
    #[test]
    fn sub_envs_equal_single_envs() {
        let p = problem("feasible");
        for (n, mode) in [(3, Autoreset::NextStep), (300, Autoreset::SameStep)] {
            let spec = Arc::new(EnvSpec::new(ActionKind::Residual, &p));
            let d = spec.obs_dim();
            let mut batch = Batch::new(p.clone(), spec.clone(), n).unwrap();
            let mut b = Bufs::new(n, d);
            let seeds: Vec<u64> = (0..n as u64).map(|i| 100 + i).collect();
            batch.reset(Some(&seeds), None, &mut b.obs).unwrap();
            let mut singles: Vec<Env> = (0..n)
                .map(|_| Env::new(p.clone(), spec.clone(), 0).unwrap())
                .collect();
            let mut so = vec![0.0f32; d];
            let mut single_pending = vec![false; n];
            for (i, e) in singles.iter_mut().enumerate() {
                e.reset(100 + i as u64, &mut so).unwrap();
                assert_eq!(&so[..], &b.obs[i * d..(i + 1) * d]);
            }
            let action: Vec<f32> = (0..n * 2).map(|j| ((j % 7) as f32 - 3.0) * 0.01).collect();
            for _ in 0..(p.n_ticks() + 20) {
                batch.check_actions(&action).unwrap();
                batch.step(&action, mode, b.view()).unwrap();
                for (i, e) in singles.iter_mut().enumerate() {
                    if mode == Autoreset::NextStep && single_pending[i] {
                        e.reset_next(&mut so).unwrap();
                        single_pending[i] = false;
                        assert!(b.reset[i] && b.rewards[i] == 0.0);
                        // The row of the step before is cleared.
                        assert!(b.final_metrics[i * METRICS_ROW].is_nan());
                    } else {
                        let out = e.step(&action[i * 2..i * 2 + 2], &mut so).unwrap();
                        assert_eq!(out.reward.to_bits(), b.rewards[i].to_bits());
                        assert_eq!(
                            (out.terminated, out.truncated),
                            (b.terminated[i], b.truncated[i])
                        );
                        if out.truncated {
                            assert_eq!(b.final_metrics[i * METRICS_ROW], e.metrics().tracking_cost);
                            if mode == Autoreset::SameStep {
                                assert_eq!(&so[..], &b.final_obs[i * d..(i + 1) * d]);
                                e.reset_next(&mut so).unwrap();
                            } else {
                                single_pending[i] = true;
                            }
                        } else {
                            assert!(b.final_metrics[i * METRICS_ROW].is_nan());
                        }
                    }
                    assert_eq!(&so[..], &b.obs[i * d..(i + 1) * d], "env {i}");
                }
            }
        }
    }

    /// The same steps on the calling thread and split over the pool give the same bits, and
    /// the counts of a step are what its flags say.
    #[test]
    fn parallel_and_serial_steps_agree() {
        let p = problem("feasible");
        let spec = Arc::new(EnvSpec::new(ActionKind::Wheels, &p));
        let (n, d) = (37, spec.obs_dim());
        let mut batches = [Parallel::Never, Parallel::Always].map(|mode| {
            let mut b = Batch::new(p.clone(), spec.clone(), n).unwrap();
            b.set_parallel(mode);
            let mut bufs = Bufs::new(n, d);
            let seeds: Vec<u64> = (0..n as u64).collect();
            b.reset(Some(&seeds), None, &mut bufs.obs).unwrap();
            (b, bufs)
        });
        let mut ended = 0;
        for k in 0..(p.n_ticks() + 40) {
            let action: Vec<f32> = (0..n * 2).map(|j| ((j + k) % 5) as f32 * 0.1).collect();
            let mut counts = Vec::new();
            for (b, bufs) in batches.iter_mut() {
                counts.push(b.step(&action, Autoreset::SameStep, bufs.view()).unwrap());
            }
            let [(_, s), (_, q)] = &batches;
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(s.obs, q.obs, "step {k}");
            assert_eq!(s.final_obs, q.final_obs);
            assert_eq!(bits(&s.rewards), bits(&q.rewards));
            assert_eq!(bits(&s.final_metrics), bits(&q.final_metrics));
            assert_eq!((&s.terminated, &s.truncated), (&q.terminated, &q.truncated));
            assert_eq!(s.reset, q.reset);
            assert_eq!(counts[0], counts[1]);
            let flags = (0..n)
                .filter(|&i| s.terminated[i] || s.truncated[i])
                .count();
            assert_eq!(counts[0].ended, flags);
            assert_eq!(counts[0].reset, flags); // SameStep resets what ended
            ended += flags;
        }
        assert_eq!(ended, n);
        assert_eq!(batches[0].0.history(), batches[1].0.history());
    }

    #[test]
    fn actions_are_checked() {
        let p = problem("ideal");
        let spec = Arc::new(EnvSpec::new(ActionKind::Wheels, &p));
        let batch = Batch::new(p.clone(), spec.clone(), 4).unwrap();
        assert_eq!(batch.check_actions(&[0.0; 6]).unwrap_err().arg, "actions");
        let mut a = [0.0f32; 8];
        a[5] = f32::NAN;
        let e = batch.check_actions(&a).unwrap_err();
        assert!(e.message.contains("row 2"), "{e}");
        assert_eq!(Batch::new(p, spec, 0).unwrap_err().arg, "num_envs");
    }

    #[test]
    fn rollout_equals_one_by_one() {
        let p = problem("feasible");
        let g0 = p.gains();
        let mut g1 = g0.to_array();
        g1[0] = 2.0;
        let gains = [g0, Gains::from_array(g1)];
        let seeds: Vec<u64> = (0..37).collect();
        let mut out = vec![EpisodeMetrics::default(); gains.len() * seeds.len()];
        rollout(&Rows::gains(&p, &gains, "gains").unwrap(), &seeds, &mut out);
        for (m, g) in gains.iter().enumerate() {
            for (r, &s) in seeds.iter().enumerate() {
                let mut sim = Sim::new(p.clone(), s);
                sim.set_gains(*g).unwrap();
                assert_eq!(out[m * seeds.len() + r], sim.run(), "gains {m} seed {s}");
            }
        }
        // The geometric law's knob rows are its gain rows: the same path, the same bits.
        let flat: Vec<f64> = gains.iter().flat_map(|g| g.to_array()).collect();
        let rows = Rows::knobs(&p, &flat, 2, 7, "knobs", false).unwrap();
        assert!(rows.rows.iter().all(|r| matches!(r, Row::Gains(_))));
        let mut again = vec![EpisodeMetrics::default(); out.len()];
        rollout(&rows, &seeds, &mut again);
        assert_eq!(out, again);
    }

    /// Rows of MPC's weights run as one batch, each row's episodes equal to those of the
    /// problem `with_knobs` of that row, bit for bit (17 seeds: chunks of 16 straddle rows).
    #[test]
    fn mpc_knob_rows_equal_each_rows_own_problem() {
        let p = problem("random_tracks_mpc");
        let w = p.law().knobs(p.config()).values;
        let rows = [w.clone(), vec![2.0 * w[0], 0.5 * w[1], w[2], 10.0 * w[3]]];
        let flat: Vec<f64> = rows.concat();
        let seeds: Vec<u64> = (500..517).collect();
        let knob_rows = Rows::knobs(&p, &flat, 2, 4, "knobs", false).unwrap();
        let mut out = vec![EpisodeMetrics::default(); 2 * seeds.len()];
        rollout(&knob_rows, &seeds, &mut out);
        for (m, row) in rows.iter().enumerate() {
            let q = Arc::new(p.with_knobs(row, "knobs").unwrap());
            let mut own = vec![EpisodeMetrics::default(); seeds.len()];
            rollout(&Rows::own(&q), &seeds, &mut own);
            assert_eq!(
                &out[m * seeds.len()..(m + 1) * seeds.len()],
                &own[..],
                "row {m}"
            );
            for &r in &[0, 16] {
                let sim_m = Sim::new(q.clone(), seeds[r]).run();
                assert_eq!(out[m * seeds.len() + r], sim_m, "row {m} seed {}", seeds[r]);
            }
        }
        // The rows differ (the weights reached the law).
        assert_ne!(out[..seeds.len()], out[seeds.len()..]);
        // Gain rows of an MPC problem still set its fallback's gains on the problem itself.
        let mut by_gains = vec![EpisodeMetrics::default(); seeds.len()];
        rollout(
            &Rows::gains(&p, &[p.gains()], "gains").unwrap(),
            &seeds,
            &mut by_gains,
        );
        assert_eq!(&by_gains[..], &out[..seeds.len()]);
    }

    #[test]
    fn bad_knob_rows_name_the_row() {
        let mpc = problem("random_tracks_mpc");
        let e = Rows::knobs(&mpc, &[1.0; 14], 2, 7, "knobs", false).unwrap_err();
        assert_eq!(
            e.to_string(),
            "knobs[0]: needs 4 values (position, heading, effort, rate), got 7"
        );
        let mut v = [1.0; 8];
        v[5] = f64::NAN;
        let e = Rows::knobs(&mpc, &v, 2, 4, "knobs", false).unwrap_err();
        assert_eq!(e.field, "knobs[1].heading", "{e}");
        let geo = problem("feasible");
        let e = Rows::knobs(&geo, &[1.0; 8], 2, 4, "knobs", false).unwrap_err();
        assert!(
            e.to_string().starts_with("knobs[0]: needs 7 values (kx, "),
            "{e}"
        );
        let e = Rows::knobs(&geo, &[-1.0; 7], 1, 7, "knobs", false).unwrap_err();
        assert_eq!(e.field, "knobs[0].kx", "{e}");
        let e = Rows::knobs(&geo, &[1.0; 7], 2, 7, "knobs", false).unwrap_err();
        assert_eq!(e.field, "knobs", "{e}");
        // No rows, whatever the width: an empty rollout.
        let none = Rows::knobs(&geo, &[], 0, 3, "knobs", false).unwrap();
        rollout(&none, &[1, 2], &mut []);
        let e = Rows::gains(&geo, &[Gains::from_array([f64::INFINITY; 7])], "gains").unwrap_err();
        assert_eq!(e.field, "gains[0].kx", "{e}");
        let e = check_rollout("knobs", 1 << 12, 1 << 12).unwrap_err();
        assert!(
            e.arg == "knobs" && e.message.contains("4096 rows x 4096 seeds"),
            "{e}"
        );
    }
}

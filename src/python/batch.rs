//! `BatchCore` and `batch_rollout`: the batch engine, writing into caller-owned numpy arrays
//! with the GIL released.

use std::sync::Arc;

use numpy::{
    PyArray1, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadwriteArray1,
    PyReadwriteArray2, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

use super::env::{build_spec, history_from, history_tuple, HistoryFields};
use super::problem::PyProblem;
use super::{env_err, interruptible};
use crate::config::Gains;
use crate::limits::MAX_THREADS;
use crate::metrics::EpisodeMetrics;
use crate::rl::batch::{
    check_rollout, metrics_row, rollout_cancellable, try_vec, Autoreset, Batch, RolloutError,
    StepBuffers, METRICS_ROW, PARALLEL_MIN_ENVS,
};
use std::sync::atomic::AtomicBool;

fn autoreset(mode: &str) -> PyResult<Autoreset> {
    match mode {
        "NextStep" | "next_step" => Ok(Autoreset::NextStep),
        "SameStep" | "same_step" => Ok(Autoreset::SameStep),
        "Disabled" | "disabled" => Ok(Autoreset::Disabled),
        other => Err(PyValueError::new_err(format!(
            "autoreset_mode: expected NextStep, SameStep or Disabled, got {other:?}"
        ))),
    }
}

fn slice_mut<'a, T: numpy::Element>(
    name: &str,
    a: &'a mut PyReadwriteArray1<'_, T>,
    len: usize,
) -> PyResult<&'a mut [T]> {
    if a.len() != len {
        return Err(PyValueError::new_err(format!(
            "{name}: expected {len} elements, got {}",
            a.len()
        )));
    }
    a.as_slice_mut()
        .map_err(|_| PyValueError::new_err(format!("{name}: must be C-contiguous")))
}

fn slice2_mut<'a, T: numpy::Element>(
    name: &str,
    a: &'a mut PyReadwriteArray2<'_, T>,
    rows: usize,
    cols: usize,
) -> PyResult<&'a mut [T]> {
    if a.shape() != [rows, cols] {
        return Err(PyValueError::new_err(format!(
            "{name}: expected shape ({rows}, {cols}), got {:?}",
            a.shape()
        )));
    }
    a.as_slice_mut()
        .map_err(|_| PyValueError::new_err(format!("{name}: must be C-contiguous")))
}

#[pyclass(name = "BatchCore", module = "diffsim_env._core")]
pub struct PyBatch {
    batch: Batch,
    mode: Autoreset,
    /// False until a reset succeeded, and again after a reset or step that failed part way.
    ready: bool,
}

#[pymethods]
impl PyBatch {
    #[new]
    #[pyo3(signature = (problem, kind, num_envs, autoreset_mode="NextStep", decision_ticks=None,
                        reward_scale=None, action_penalty=None, collision_penalty=None,
                        lookahead=None, gain_low=None, gain_high=None,
                        residual_scale=None, baseline_reward=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        problem: &PyProblem,
        kind: &str,
        num_envs: i128,
        autoreset_mode: &str,
        decision_ticks: Option<i128>,
        reward_scale: Option<f64>,
        action_penalty: Option<f64>,
        collision_penalty: Option<f64>,
        lookahead: Option<Vec<i128>>,
        gain_low: Option<Vec<f64>>,
        gain_high: Option<Vec<f64>>,
        residual_scale: Option<f64>,
        baseline_reward: Option<bool>,
    ) -> PyResult<Self> {
        let mode = autoreset(autoreset_mode)?;
        let spec = build_spec(
            problem,
            kind,
            decision_ticks,
            reward_scale,
            action_penalty,
            collision_penalty,
            lookahead,
            gain_low,
            gain_high,
            residual_scale,
            baseline_reward,
        )?;
        let n = super::env::count("num_envs", num_envs)?;
        let batch = Batch::new(problem.inner.clone(), Arc::new(spec), n).map_err(env_err)?;
        Ok(Self {
            batch,
            mode,
            ready: false,
        })
    }

    /// Reset into `obs` (N, obs_dim): with `seeds` (N,) uint64 if given, else each
    /// sub-environment's next seed; only where `mask` (N,) is true if given.
    #[pyo3(signature = (obs, seeds=None, mask=None))]
    fn reset(
        &mut self,
        py: Python<'_>,
        mut obs: PyReadwriteArray2<'_, f32>,
        seeds: Option<PyReadonlyArray1<'_, u64>>,
        mask: Option<PyReadonlyArray1<'_, bool>>,
    ) -> PyResult<()> {
        let n = self.batch.len();
        let d = self.batch.spec().obs_dim();
        let obs = slice2_mut("obs", &mut obs, n, d)?;
        let seeds = match &seeds {
            Some(s) if s.len() != n => {
                return Err(PyValueError::new_err(format!(
                    "seed: expected {n} seeds, got {}",
                    s.len()
                )))
            }
            Some(s) => Some(
                s.as_slice()
                    .map_err(|_| PyValueError::new_err("seed: not contiguous"))?,
            ),
            None => None,
        };
        let mask = match &mask {
            Some(m) if m.len() != n => {
                return Err(PyValueError::new_err(format!(
                    "reset_mask: expected {n} flags"
                )))
            }
            Some(m) => Some(
                m.as_slice()
                    .map_err(|_| PyValueError::new_err("reset_mask: not contiguous"))?,
            ),
            None => None,
        };
        self.ready = false;
        let batch = &mut self.batch;
        let res = if batch.len() >= PARALLEL_MIN_ENVS
            && batch.envs()[0].sim().base_problem().is_randomized()
        {
            // Drawing many randomized tasks takes a while: stay interruptible.
            let cancel = AtomicBool::new(false);
            interruptible(py, &cancel, || {
                batch.reset_cancellable(seeds, mask, obs, &cancel)
            })?
        } else {
            py.detach(|| batch.reset(seeds, mask, obs))
        };
        res.map_err(env_err)?;
        self.ready = true;
        Ok(())
    }

    /// Step every sub-environment with `actions` (N, action_dim) float32, writing into the
    /// given arrays.
    #[allow(clippy::too_many_arguments)]
    fn step(
        &mut self,
        py: Python<'_>,
        actions: PyReadonlyArray2<'_, f32>,
        mut obs: PyReadwriteArray2<'_, f32>,
        mut rewards: PyReadwriteArray1<'_, f64>,
        mut terminated: PyReadwriteArray1<'_, bool>,
        mut truncated: PyReadwriteArray1<'_, bool>,
        mut final_obs: PyReadwriteArray2<'_, f32>,
        mut final_metrics: PyReadwriteArray2<'_, f64>,
        mut reset: PyReadwriteArray1<'_, bool>,
    ) -> PyResult<()> {
        if !self.ready {
            return Err(PyRuntimeError::new_err(
                "step: call reset() first (the environments were never reset, or the last \
                 reset or step failed)",
            ));
        }
        let n = self.batch.len();
        let d = self.batch.spec().obs_dim();
        let a = self.batch.spec().action_dim();
        if actions.shape() != [n, a] {
            return Err(PyValueError::new_err(format!(
                "actions: expected shape ({n}, {a}), got {:?}",
                actions.shape()
            )));
        }
        let acts = actions
            .as_slice()
            .map_err(|_| PyValueError::new_err("actions: must be C-contiguous"))?;
        self.batch.check_actions(acts).map_err(env_err)?;
        let out = StepBuffers {
            obs: slice2_mut("obs", &mut obs, n, d)?,
            rewards: slice_mut("rewards", &mut rewards, n)?,
            terminated: slice_mut("terminated", &mut terminated, n)?,
            truncated: slice_mut("truncated", &mut truncated, n)?,
            final_obs: slice2_mut("final_obs", &mut final_obs, n, d)?,
            final_metrics: slice2_mut("final_metrics", &mut final_metrics, n, METRICS_ROW)?,
            reset: slice_mut("reset", &mut reset, n)?,
        };
        let (batch, mode) = (&mut self.batch, self.mode);
        let res = py.detach(|| batch.step(acts, mode, out));
        if res.is_err() {
            self.ready = false;
        }
        res.map_err(env_err)
    }

    /// `(histories, pending)`: each sub-environment's `(base_seed, episode, actions,
    /// log_from)` and the NextStep reset flags, what `replay` needs (for pickling).
    fn history(&self) -> (Vec<HistoryFields>, Vec<bool>) {
        let h = self.batch.history().into_iter().map(history_tuple);
        (h.collect(), self.batch.pending().to_vec())
    }

    /// Rebuild the state of a `history()` by replaying it (deterministic, bit for bit).
    fn replay(&mut self, py: Python<'_>, state: (Vec<HistoryFields>, Vec<bool>)) -> PyResult<()> {
        let (h, pending) = state;
        let h: Vec<_> = h.into_iter().map(history_from).collect();
        let batch = &mut self.batch;
        py.detach(|| batch.replay(&h, &pending)).map_err(env_err)?;
        // A replayed batch is where the pickled one was: reset and ready to step.
        self.ready = true;
        Ok(())
    }

    /// The seed of each sub-environment's current episode.
    fn episode_seeds<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<u64>> {
        let seeds: Vec<u64> = self.batch.envs().iter().map(|e| e.sim().seed()).collect();
        PyArray1::from_vec(py, seeds)
    }

    #[getter]
    fn num_envs(&self) -> usize {
        self.batch.len()
    }
    #[getter]
    fn obs_dim(&self) -> usize {
        self.batch.spec().obs_dim()
    }
    /// Lower and upper bounds of each observation column.
    #[getter]
    fn obs_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        self.batch.spec().obs_bounds()
    }
    #[getter]
    fn action_dim(&self) -> usize {
        self.batch.spec().action_dim()
    }
}

/// Below this many ticks of work a rollout runs on the calling thread without a watcher
/// (it ends within milliseconds anyway).
const WATCH_MIN_TICKS: usize = 1_000_000;

/// Whole episodes for every row of `gains` (M, 7) and every seed (R,): an (M, R, 7) array of
/// `tracking_cost, rms_pos, rms_heading, final_error, collided, tracking_cost_legacy, ticks`. Ctrl-C stops it
/// within a fraction of a second with `KeyboardInterrupt`.
#[pyfunction]
#[pyo3(signature = (problem, gains, seeds, threads=None))]
pub fn batch_rollout<'py>(
    py: Python<'py>,
    problem: &PyProblem,
    gains: PyReadonlyArray2<'py, f64>,
    seeds: PyReadonlyArray1<'py, u64>,
    threads: Option<i128>,
) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let shape = gains.shape();
    if shape.len() != 2 || shape[1] != 7 {
        return Err(PyValueError::new_err(format!(
            "gains: expected shape (M, 7), got {shape:?}"
        )));
    }
    let threads = match threads {
        None => None,
        Some(t) if (1..=MAX_THREADS as i128).contains(&t) => Some(t as usize),
        Some(t) => {
            return Err(PyValueError::new_err(format!(
                "threads: must be in [1, {MAX_THREADS}], got {t}"
            )))
        }
    };
    let (m, r) = (shape[0], seeds.len());
    check_rollout(m, r).map_err(env_err)?;
    let g = gains
        .as_slice()
        .map_err(|_| PyValueError::new_err("gains: must be C-contiguous"))?;
    let rows: Vec<Gains> = g
        .chunks(7)
        .enumerate()
        .map(|(m, row)| {
            let gains = Gains::from_array(row.try_into().expect("rows of 7"));
            gains.validate(&format!("gains[{m}]")).map(|_| gains)
        })
        .collect::<Result<_, _>>()
        .map_err(super::config_err)?;
    let seeds = seeds
        .as_slice()
        .map_err(|_| PyValueError::new_err("seeds: must be contiguous"))?
        .to_vec();
    let p = problem.inner.clone();
    let mut out = try_vec("gains", m * r, EpisodeMetrics::default()).map_err(env_err)?;
    let cancel = AtomicBool::new(false);
    let work = |out: &mut Vec<EpisodeMetrics>| -> PyResult<()> {
        let run = |out: &mut Vec<EpisodeMetrics>| {
            rollout_cancellable(&p, &rows, &seeds, out, &cancel).map_err(|e| match e {
                RolloutError::Refused(e) | RolloutError::Episode(e) => env_err(e),
                RolloutError::Cancelled => PyRuntimeError::new_err("batch_rollout: interrupted"),
            })
        };
        match threads {
            None => run(out),
            Some(t) => rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .map_err(|e| PyRuntimeError::new_err(format!("threads: {e}")))?
                .install(|| run(out)),
        }
    };
    let ticks = (m * r).saturating_mul(p.n_ticks());
    if ticks < WATCH_MIN_TICKS && !p.is_randomized() {
        py.detach(|| work(&mut out))?;
    } else {
        interruptible(py, &cancel, || work(&mut out))??;
    }
    let mut flat = try_vec("gains", m * r * METRICS_ROW, 0.0).map_err(env_err)?;
    for (row, metrics) in flat.chunks_mut(METRICS_ROW).zip(&out) {
        row.copy_from_slice(&metrics_row(metrics));
    }
    drop(out);
    let arr = PyArray1::from_vec(py, flat);
    arr.reshape([m, r, METRICS_ROW])
}

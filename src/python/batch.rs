//! `BatchCore` and `batch_rollout`: the batch engine, writing into caller-owned numpy arrays
//! with the GIL released.

use std::sync::Arc;

use numpy::{
    PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::env::{build_spec, history_from, history_tuple, HistoryFields};
use super::problem::PyProblem;
use super::{env_err, interruptible};
use crate::config::Gains;
use crate::limits::MAX_THREADS;
use crate::metrics::EpisodeMetrics;
use crate::rl::batch::{
    check_rollout, metrics_row, rollout_cancellable, try_vec, Autoreset, Batch, RolloutError, Rows,
    StepBuffers, METRICS_ROW,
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

/// The output arrays of a batch, allocated once by the batch and handed to Python once
/// (`BatchCore.buffers`): a step writes into them without extracting or borrow-checking an
/// argument per call.
struct Buffers {
    obs: Py<PyArray2<f32>>,
    rewards: Py<PyArray1<f64>>,
    terminated: Py<PyArray1<bool>>,
    truncated: Py<PyArray1<bool>>,
    final_obs: Py<PyArray2<f32>>,
    final_metrics: Py<PyArray2<f64>>,
    reset: Py<PyArray1<bool>>,
}

/// A C-contiguous array the batch allocated, as a slice.
///
/// # Safety
/// The array must be one of the batch's own [`Buffers`] (C-contiguous, never resized: the
/// batch holds a reference) and no other Rust reference to its data may be alive. Python code
/// running on another thread while the GIL is released may write to it, as it may to any
/// array passed to a call that releases the GIL; the values are plain numbers.
#[allow(clippy::mut_from_ref)] // the contract above: the buffers are the batch's own
unsafe fn own<'a, T: numpy::Element, D: numpy::ndarray::Dimension>(
    a: &'a Bound<'_, numpy::PyArray<T, D>>,
) -> &'a mut [T] {
    a.as_slice_mut()
        .expect("the batch's buffers are C-contiguous")
}

impl Buffers {
    fn new(py: Python<'_>, n: usize, d: usize) -> Self {
        Self {
            obs: PyArray2::zeros(py, [n, d], false).unbind(),
            rewards: PyArray1::zeros(py, n, false).unbind(),
            terminated: PyArray1::zeros(py, n, false).unbind(),
            truncated: PyArray1::zeros(py, n, false).unbind(),
            final_obs: PyArray2::zeros(py, [n, d], false).unbind(),
            final_metrics: PyArray2::zeros(py, [n, METRICS_ROW], false).unbind(),
            reset: PyArray1::zeros(py, n, false).unbind(),
        }
    }
}

#[pyclass(name = "BatchCore", module = "diffsim_env._core")]
pub struct PyBatch {
    batch: Batch,
    mode: Autoreset,
    /// False until a reset succeeded, and again after a reset or step that failed part way.
    ready: bool,
    bufs: Buffers,
}

/// Resets of a randomized problem from which a reset watches for Ctrl-C (drawing that many
/// tasks takes a while).
const WATCH_MIN_RESETS: usize = 256;

#[pymethods]
impl PyBatch {
    #[new]
    #[pyo3(signature = (problem, kind, num_envs, autoreset_mode="NextStep", **settings))]
    fn new(
        py: Python<'_>,
        problem: &PyProblem,
        kind: &str,
        num_envs: i128,
        autoreset_mode: &str,
        settings: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let mode = autoreset(autoreset_mode)?;
        let spec = build_spec(problem, kind, settings)?;
        let n = super::env::count("num_envs", num_envs)?;
        let batch = Batch::new(problem.inner.clone(), Arc::new(spec), n).map_err(env_err)?;
        let bufs = Buffers::new(py, n, batch.spec().obs_dim());
        Ok(Self {
            batch,
            mode,
            ready: false,
            bufs,
        })
    }

    /// The arrays every call writes into, allocated once: `(obs (N, obs_dim) float32,
    /// rewards (N,) float64, terminated (N,) bool, truncated (N,) bool, final_obs (N,
    /// obs_dim) float32, final_metrics (N, 8) float64, reset (N,) bool)`.
    #[getter]
    #[allow(clippy::type_complexity)]
    fn buffers<'py>(
        &self,
        py: Python<'py>,
    ) -> (
        Bound<'py, PyArray2<f32>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray2<f32>>,
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray1<bool>>,
    ) {
        let b = &self.bufs;
        (
            b.obs.bind(py).clone(),
            b.rewards.bind(py).clone(),
            b.terminated.bind(py).clone(),
            b.truncated.bind(py).clone(),
            b.final_obs.bind(py).clone(),
            b.final_metrics.bind(py).clone(),
            b.reset.bind(py).clone(),
        )
    }

    /// Reset into `buffers`' observations: with `seeds` (N,) uint64 if given, else each
    /// sub-environment's next seed; only where `mask` (N,) is true if given.
    #[pyo3(signature = (seeds=None, mask=None))]
    fn reset(
        &mut self,
        py: Python<'_>,
        seeds: Option<PyReadonlyArray1<'_, u64>>,
        mask: Option<PyReadonlyArray1<'_, bool>>,
    ) -> PyResult<()> {
        let n = self.batch.len();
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
        let obs_arr = self.bufs.obs.bind(py);
        // SAFETY: the batch's own buffer, and the only reference to it in this call.
        let obs = unsafe { own(obs_arr) };
        let batch = &mut self.batch;
        let res = if batch.len() >= WATCH_MIN_RESETS
            && batch.envs()[0].sim().base_problem().is_randomized()
        {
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

    /// Step every sub-environment with `actions` (N, action_dim) float32, C-contiguous,
    /// writing into `buffers`; returns `(ended, reset)`: how many episodes ended in this
    /// step and how many sub-environments it reset (0 and 0 on most steps).
    fn step(
        &mut self,
        py: Python<'_>,
        actions: &Bound<'_, PyArray2<f32>>,
    ) -> PyResult<(usize, usize)> {
        if !self.ready {
            return Err(PyRuntimeError::new_err(
                "step: call reset() first (the environments were never reset, or the last \
                 reset or step failed)",
            ));
        }
        let n = self.batch.len();
        let a = self.batch.spec().action_dim();
        if actions.shape() != [n, a] {
            return Err(PyValueError::new_err(format!(
                "actions: expected shape ({n}, {a}), got {:?}",
                actions.shape()
            )));
        }
        // SAFETY: read with the GIL held and copied into the batch's record before the GIL is
        // released; no Rust reference to it is alive (a read-only borrow would only add the
        // cost of the borrow check).
        let acts = unsafe { actions.as_slice() }
            .map_err(|_| PyValueError::new_err("actions: must be C-contiguous"))?;
        self.batch.check_actions(acts).map_err(env_err)?;
        // Copied into the batch's record while the caller's array is held, and before any
        // mutable view of the buffers exists (the actions could be a view of one of them).
        self.batch.stage(acts).map_err(env_err)?;
        let b = &self.bufs;
        let (obs, rewards, terminated, truncated, final_obs, final_metrics, reset) = (
            b.obs.bind(py),
            b.rewards.bind(py),
            b.terminated.bind(py),
            b.truncated.bind(py),
            b.final_obs.bind(py),
            b.final_metrics.bind(py),
            b.reset.bind(py),
        );
        // SAFETY: the batch's own buffers, each referenced once in this call.
        let out = unsafe {
            StepBuffers {
                obs: own(obs),
                rewards: own(rewards),
                terminated: own(terminated),
                truncated: own(truncated),
                final_obs: own(final_obs),
                final_metrics: own(final_metrics),
                reset: own(reset),
            }
        };
        let (batch, mode) = (&mut self.batch, self.mode);
        let res = py.detach(|| batch.step_staged(mode, out));
        match res {
            Ok(c) => Ok((c.ended, c.reset)),
            Err(e) => {
                self.ready = false;
                Err(env_err(e))
            }
        }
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

/// Whole episodes for every row and every seed (R,): an (M, R, 7) array of `tracking_cost,
/// rms_pos, rms_heading, final_error, collided, tracking_cost_legacy, ticks`. The rows are
/// `knobs` (M, K), rows of the problem's law's knobs (`Problem.knobs`; with `filter`, the
/// filter's process noise after them: `Problem.tuning_knobs(filter=True)`), or `gains` (M, 7),
/// rows of the geometric law's gains whatever the law (with MPC, its fallback's); neither:
/// one row, the problem as it is. Ctrl-C stops it within a fraction of a second with
/// `KeyboardInterrupt`.
#[pyfunction]
#[pyo3(signature = (problem, knobs, seeds, threads=None, *, gains=None, filter=false))]
pub fn batch_rollout<'py>(
    py: Python<'py>,
    problem: &PyProblem,
    knobs: Option<PyReadonlyArray2<'py, f64>>,
    seeds: PyReadonlyArray1<'py, u64>,
    threads: Option<i128>,
    gains: Option<PyReadonlyArray2<'py, f64>>,
    filter: bool,
) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let threads = match threads {
        None => None,
        Some(t) if (1..=MAX_THREADS as i128).contains(&t) => Some(t as usize),
        Some(t) => {
            return Err(PyValueError::new_err(format!(
                "threads: must be in [1, {MAX_THREADS}], got {t}"
            )))
        }
    };
    let p = &problem.inner;
    let r = seeds.len();
    let rows = match (&knobs, &gains) {
        (Some(_), Some(_)) => {
            return Err(PyTypeError::new_err(
                "batch_rollout: give knobs or gains (gain rows), not both",
            ))
        }
        (None, None) => Rows::own(p),
        (Some(a), None) => {
            let shape = a.shape();
            check_rollout("knobs", shape[0], r).map_err(env_err)?;
            let v = a
                .as_slice()
                .map_err(|_| PyValueError::new_err("knobs: must be C-contiguous"))?;
            Rows::knobs(p, v, shape[0], shape[1], "knobs", filter).map_err(super::config_err)?
        }
        (None, Some(a)) => {
            let shape = a.shape();
            if shape[1] != 7 {
                return Err(PyValueError::new_err(format!(
                    "gains: expected shape (M, 7), got {shape:?}"
                )));
            }
            check_rollout("gains", shape[0], r).map_err(env_err)?;
            let g = a
                .as_slice()
                .map_err(|_| PyValueError::new_err("gains: must be C-contiguous"))?;
            let rows: Vec<Gains> = g
                .chunks_exact(7)
                .map(|row| Gains::from_array(row.try_into().expect("rows of 7")))
                .collect();
            Rows::gains(p, &rows, "gains").map_err(super::config_err)?
        }
    };
    let m = rows.len();
    let seeds = seeds
        .as_slice()
        .map_err(|_| PyValueError::new_err("seeds: must be contiguous"))?
        .to_vec();
    let mut out = try_vec(rows.arg(), m * r, EpisodeMetrics::default()).map_err(env_err)?;
    let cancel = AtomicBool::new(false);
    let work = |out: &mut Vec<EpisodeMetrics>| -> PyResult<()> {
        let run = |out: &mut Vec<EpisodeMetrics>| {
            rollout_cancellable(&rows, &seeds, out, &cancel).map_err(|e| match e {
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
    let mut flat = try_vec(rows.arg(), m * r * METRICS_ROW, 0.0).map_err(env_err)?;
    for (row, metrics) in flat.chunks_mut(METRICS_ROW).zip(&out) {
        row.copy_from_slice(&metrics_row(metrics));
    }
    drop(out);
    let arr = PyArray1::from_vec(py, flat);
    arr.reshape([m, r, METRICS_ROW])
}

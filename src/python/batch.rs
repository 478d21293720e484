//! `BatchCore` and `batch_rollout`: the batch engine, writing into caller-owned numpy arrays
//! with the GIL released.

use std::sync::Arc;

use numpy::{
    PyArray1, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadwriteArray1,
    PyReadwriteArray2, PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use super::env::{build_spec, history_from, history_tuple, HistoryFields};
use super::env_err;
use super::problem::PyProblem;
use crate::batch::{metrics_row, rollout, Autoreset, Batch, StepBuffers, METRICS_ROW};
use crate::config::Gains;
use crate::metrics::EpisodeMetrics;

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
}

#[pymethods]
impl PyBatch {
    #[new]
    #[pyo3(signature = (problem, kind, num_envs, autoreset_mode="NextStep", decision_ticks=None,
                        reward_scale=None, action_penalty=None, collision_penalty=None,
                        lookahead=None, gain_low=None, gain_high=None))]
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
        )?;
        let n = super::env::count("num_envs", num_envs)?;
        let batch = Batch::new(problem.inner.clone(), Arc::new(spec), n).map_err(env_err)?;
        Ok(Self { batch, mode })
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
        let batch = &mut self.batch;
        py.detach(|| batch.reset(seeds, mask, obs));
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
        py.detach(|| batch.step(acts, mode, out)).map_err(env_err)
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
        py.detach(|| batch.replay(&h, &pending)).map_err(env_err)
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

/// Whole episodes for every row of `gains` (M, 7) and every seed (R,): an (M, R, 6) array of
/// `tracking_cost, rms_pos, rms_heading, final_error, collided, ticks`.
#[pyfunction]
#[pyo3(signature = (problem, gains, seeds, threads=None))]
pub fn batch_rollout<'py>(
    py: Python<'py>,
    problem: &PyProblem,
    gains: PyReadonlyArray2<'py, f64>,
    seeds: PyReadonlyArray1<'py, u64>,
    threads: Option<usize>,
) -> PyResult<Bound<'py, PyArray3<f64>>> {
    let shape = gains.shape();
    if shape.len() != 2 || shape[1] != 7 {
        return Err(PyValueError::new_err(format!(
            "gains: expected shape (M, 7), got {shape:?}"
        )));
    }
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
    let (m, r) = (rows.len(), seeds.len());
    let p = problem.inner.clone();
    let mut out = vec![EpisodeMetrics::default(); m * r];
    let run = |out: &mut Vec<EpisodeMetrics>| rollout(&p, &rows, &seeds, out);
    let res: PyResult<()> = py.detach(|| match threads {
        None => {
            run(&mut out);
            Ok(())
        }
        Some(0) => Err(PyValueError::new_err("threads: must be >= 1, got 0")),
        Some(t) => rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .map_err(|e| PyValueError::new_err(format!("threads: {e}")))
            .map(|pool| pool.install(|| run(&mut out))),
    });
    res?;
    let flat: Vec<f64> = out.iter().flat_map(metrics_row).collect();
    let arr = PyArray1::from_vec(py, flat);
    arr.reshape([m, r, METRICS_ROW])
}

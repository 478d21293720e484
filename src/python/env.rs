//! `EnvCore`: the Rust side of the Gymnasium environments (actions, observations, rewards).

use std::sync::Arc;

use numpy::{
    PyArray1, PyArrayDescrMethods, PyArrayMethods, PyReadonlyArray1, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::problem::PyProblem;
use super::{env_err, metrics_dict, seed_or_random};
use crate::rl::env::{ActionKind, Env, EnvHistory, EnvSettings, EnvSpec, SETTING_FIELDS};

/// Parse the action kind name.
pub(crate) fn action_kind(kind: &str) -> PyResult<ActionKind> {
    match kind {
        "wheels" => Ok(ActionKind::Wheels),
        "residual" => Ok(ActionKind::Residual),
        "gains" => Ok(ActionKind::Gains),
        other => Err(PyValueError::new_err(format!(
            "kind: expected 'wheels', 'residual' or 'gains', got {other:?}"
        ))),
    }
}

/// A non-negative integer argument.
pub(crate) fn count(name: &str, v: i128) -> PyResult<usize> {
    usize::try_from(v).map_err(|_| {
        PyValueError::new_err(format!("{name}: must be a non-negative integer, got {v}"))
    })
}

/// Build and validate an [`EnvSpec`] of `kind` from the keyword arguments `settings`
/// (an [`EnvSettings`]; names and defaults are its own): an error names the argument.
pub(crate) fn build_spec(
    problem: &PyProblem,
    kind: &str,
    settings: Option<&Bound<'_, PyDict>>,
) -> PyResult<EnvSpec> {
    let kind = action_kind(kind)?;
    let settings: EnvSettings = match settings {
        None => EnvSettings::default(),
        Some(d) => {
            let mut de = pythonize::Depythonizer::from_object(d.as_any());
            serde_path_to_error::deserialize(&mut de).map_err(|e| {
                // The argument, not the item: `lookahead`, not `lookahead[0]`.
                let path = e.path().to_string();
                let arg = path
                    .split(['[', '.'])
                    .next()
                    .unwrap_or_default()
                    .to_string();
                let msg = e.inner().to_string();
                if arg.is_empty() || arg == "?" {
                    PyValueError::new_err(msg)
                } else {
                    PyValueError::new_err(format!("{arg}: {msg}"))
                }
            })?
        }
    };
    settings.spec(kind, &problem.inner).map_err(env_err)
}

/// An action as f32: a 1-D float32 array without a copy; anything else goes through
/// `numpy.asarray` and must be a real (float or integer) array of shape `(n,)`: the rule of the
/// vector environment, so both accept the same actions (no bools, complex numbers, objects
/// or strings).
pub(crate) fn with_action<R>(
    action: &Bound<'_, PyAny>,
    n: usize,
    f: impl FnOnce(&[f32]) -> PyResult<R>,
) -> PyResult<R> {
    if let Ok(a) = action.cast::<numpy::PyArray1<f32>>() {
        let ro: PyReadonlyArray1<f32> = a.readonly();
        if let Ok(s) = ro.as_slice() {
            return f(s);
        }
    }
    let py = action.py();
    let np = py.import("numpy")?;
    let arr = np.call_method1("asarray", (action,)).map_err(|_| {
        PyValueError::new_err(format!(
            "action: expected {n} numbers, got {}",
            type_name(action)
        ))
    })?;
    let arr = arr
        .cast::<numpy::PyUntypedArray>()
        .map_err(|_| PyValueError::new_err("action: expected an array of numbers"))?;
    let kind = arr.dtype().kind();
    if !matches!(kind, b'f' | b'i' | b'u') {
        return Err(PyValueError::new_err(format!(
            "action: expected a float array, got dtype {}",
            arr.dtype()
        )));
    }
    if arr.ndim() != 1 || arr.len() != n {
        return Err(PyValueError::new_err(format!(
            "action: expected shape ({n},), got {:?}",
            arr.shape()
        )));
    }
    let wide: Vec<f64> = arr
        .call_method1("astype", ("float64",))?
        .extract()
        .map_err(|_| PyValueError::new_err(format!("action: expected {n} numbers")))?;
    if let Some(v) = wide
        .iter()
        .find(|v| !v.is_finite() || v.abs() > f64::from(f32::MAX))
    {
        return Err(PyValueError::new_err(format!(
            "action: must be finite float32 values, got {v}"
        )));
    }
    let v: Vec<f32> = wide.iter().map(|&x| x as f32).collect();
    f(&v)
}

/// The type name of `v`, for messages.
pub(crate) fn type_name(v: &Bound<'_, PyAny>) -> String {
    v.get_type()
        .name()
        .map(|s| s.to_string())
        .unwrap_or_default()
}

/// An [`EnvHistory`] as Python sees it: `(base_seed, episode, actions, log_from)`.
pub(crate) type HistoryFields = (u64, u64, Vec<f32>, Option<usize>);
type HistoryTuple = (bool, HistoryFields);

pub(crate) fn history_tuple(h: EnvHistory) -> HistoryFields {
    (h.base_seed, h.episode, h.actions, h.log_from)
}

pub(crate) fn history_from(h: HistoryFields) -> EnvHistory {
    EnvHistory {
        base_seed: h.0,
        episode: h.1,
        actions: h.2,
        log_from: h.3,
    }
}

#[pyclass(name = "EnvCore", module = "diffsim_env._core")]
pub struct PyEnvCore {
    env: Env,
    obs: Vec<f32>,
    /// Whether a reset has fixed the seed sequence.
    seeded: bool,
    /// Whether the last reset succeeded (stepping needs one).
    ready: bool,
}

#[pymethods]
impl PyEnvCore {
    #[new]
    #[pyo3(signature = (problem, kind, **settings))]
    fn new(
        problem: &PyProblem,
        kind: &str,
        settings: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let spec = build_spec(problem, kind, settings)?;
        let n = spec.obs_dim();
        let env = Env::new(problem.inner.clone(), Arc::new(spec), 0).map_err(env_err)?;
        Ok(Self {
            env,
            obs: vec![0.0; n],
            seeded: false,
            ready: false,
        })
    }

    /// Start an episode; returns the first observation. `seed=None` continues the seed
    /// sequence of the last seeded reset (a random one if there was none).
    #[pyo3(signature = (seed=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        self.ready = false;
        let res = match seed {
            Some(s) if !s.is_none() => {
                let s = seed_or_random(Some(s))?;
                self.seeded = true;
                self.env.reset(s, &mut self.obs)
            }
            _ if self.seeded => self.env.reset_next(&mut self.obs),
            _ => {
                self.seeded = true;
                self.env.reset(seed_or_random(None)?, &mut self.obs)
            }
        };
        res.map_err(env_err)?;
        self.ready = true;
        Ok(PyArray1::from_slice(py, &self.obs))
    }

    /// The seed of the current episode.
    #[getter]
    fn episode_seed(&self) -> u64 {
        self.env.sim().seed()
    }

    /// One step: `(observation, reward, terminated, truncated)`.
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, f64, bool, bool)> {
        if !self.ready {
            return Err(PyRuntimeError::new_err(
                "step: call reset() first (the environment was never reset, or its last reset \
                 failed)",
            ));
        }
        let n = self.env.spec().action_dim();
        let env = &mut self.env;
        let obs = &mut self.obs;
        let out = with_action(action, n, |a| env.step(a, obs).map_err(env_err))?;
        Ok((
            PyArray1::from_slice(py, obs),
            out.reward,
            out.terminated,
            out.truncated,
        ))
    }

    /// Metrics of the episode so far.
    fn metrics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        metrics_dict(py, &self.env.metrics())
    }

    /// `(seeded, base_seed, episode, actions, log_from)`: what `replay` needs to rebuild
    /// this environment exactly (for pickling).
    fn history(&self) -> HistoryTuple {
        (self.seeded, history_tuple(self.env.history()))
    }

    /// Rebuild the state of a `history()` by replaying it (deterministic, bit for bit).
    fn replay(&mut self, state: HistoryTuple) -> PyResult<()> {
        let (seeded, h) = state;
        if seeded {
            self.env
                .replay(&history_from(h), &mut self.obs)
                .map_err(env_err)?;
        }
        self.seeded = seeded;
        // A replayed environment is where the pickled one was (reset, if it had been).
        self.ready = seeded;
        Ok(())
    }

    /// Record every tick from now on (for replays; slows stepping down).
    fn enable_log(&mut self) -> PyResult<()> {
        self.env.enable_log().map_err(super::sim_err)
    }

    /// The ticks of the current episode recorded since `enable_log`, as `Sim.log()`.
    fn log<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        super::sim::log_dict(py, self.env.sim().log().map_err(super::sim_err)?)
    }

    /// The gains a gain action maps to (clipped to [-1, 1]).
    fn gains_for(&self, action: &Bound<'_, PyAny>) -> PyResult<[f64; 7]> {
        let spec = self.env.spec().clone();
        let g0 = self.env.sim().problem().gains();
        with_action(action, 7, |a| {
            if a.len() != 7 {
                return Err(PyValueError::new_err("action: expected 7 numbers"));
            }
            Ok(spec.gains_for(g0, a).to_array())
        })
    }

    /// The environment's settings (the keyword arguments after `kind`) in order, each as
    /// `(name, kind of value)`: the one list every Python class reads.
    #[staticmethod]
    fn settings_fields() -> Vec<(&'static str, &'static str)> {
        SETTING_FIELDS.to_vec()
    }

    #[getter]
    fn obs_dim(&self) -> usize {
        self.env.spec().obs_dim()
    }
    /// Lower and upper bounds of each observation column.
    #[getter]
    fn obs_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        self.env.spec().obs_bounds()
    }
    #[getter]
    fn action_dim(&self) -> usize {
        self.env.spec().action_dim()
    }
    #[getter]
    fn decision_ticks(&self) -> usize {
        self.env.spec().decision_ticks
    }
    #[getter]
    fn lookahead(&self) -> Vec<usize> {
        self.env.spec().lookahead.clone()
    }
    #[getter]
    fn gain_low(&self) -> [f64; 7] {
        self.env.spec().gain_low
    }
    #[getter]
    fn gain_high(&self) -> [f64; 7] {
        self.env.spec().gain_high
    }
    #[getter]
    fn gains(&self) -> [f64; 7] {
        self.env.sim().gains().to_array()
    }
    #[getter]
    fn k(&self) -> usize {
        self.env.sim().k()
    }
    #[getter]
    fn pose(&self) -> (f64, f64, f64) {
        let p = self.env.sim().pose();
        (p.x, p.y, p.theta)
    }
    #[getter]
    fn estimate(&self) -> (f64, f64, f64) {
        let p = self.env.sim().estimate();
        (p.x, p.y, p.theta)
    }
    #[getter]
    fn over(&self) -> bool {
        self.env.is_over()
    }
    #[getter]
    fn problem(&self) -> PyProblem {
        PyProblem {
            inner: self.env.sim().problem().clone(),
        }
    }
}

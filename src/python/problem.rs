//! `Problem`: a validated, planned problem.

use std::path::PathBuf;
use std::sync::Arc;

use numpy::PyArray1;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};

use super::config_err;
use crate::config::{from_serde_error, Gains, ProblemConfig};
use crate::error::ConfigError;
use crate::limits::{MAX_DOCUMENT_NODES, MAX_NESTING_DEPTH};
use crate::problem::Problem;

/// A validated problem with its planned reference. Build it with `diffsim_env.load_problem`.
#[pyclass(name = "Problem", module = "diffsim_env._core", frozen)]
pub struct PyProblem {
    pub(crate) inner: Arc<Problem>,
}

impl PyProblem {
    pub(crate) fn new(p: Problem) -> Self {
        Self { inner: Arc::new(p) }
    }
}

/// A sequence of real numbers for `arg` (a knob row).
pub(crate) fn knob_values(arg: &str, values: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    reject_non_real(arg, values)?;
    values
        .extract()
        .map_err(|_| PyValueError::new_err(format!("{arg}: expected a sequence of numbers")))
}

/// A `TypeError` naming `arg` if `obj` (a number or a sequence of them) holds a bool or a
/// complex number: Python would turn `True` into 1.0 and numpy `1+0j` into 1.0 silently.
pub(crate) fn reject_non_real(arg: &str, obj: &Bound<'_, PyAny>) -> PyResult<()> {
    let bad = |v: &Bound<'_, PyAny>| -> bool {
        v.is_instance_of::<PyBool>()
            || v.is_instance_of::<pyo3::types::PyComplex>()
            || v.is_instance_of::<pyo3::types::PyBytes>()
            || v.is_instance_of::<pyo3::types::PyByteArray>()
            || v.getattr("dtype")
                .and_then(|d| d.getattr("kind"))
                .and_then(|k| k.extract::<String>())
                .is_ok_and(|k| !matches!(k.as_str(), "f" | "i" | "u"))
    };
    if bad(obj) {
        return Err(PyTypeError::new_err(format!(
            "{arg}: expected real numbers, got {}",
            obj.repr()?
        )));
    }
    if obj.is_instance_of::<PyString>() {
        return Ok(());
    }
    if let Ok(items) = obj.try_iter() {
        for item in items.take(64) {
            let item = item?;
            if bad(&item) {
                return Err(PyTypeError::new_err(format!(
                    "{arg}: expected real numbers, got {}",
                    item.repr()?
                )));
            }
        }
    }
    Ok(())
}

/// `gains` as seven finite numbers.
pub(crate) fn gains_from(arg: &str, gains: &Bound<'_, PyAny>) -> PyResult<Gains> {
    reject_non_real(arg, gains)?;
    let v: Vec<f64> = gains.extract().map_err(|_| {
        pyo3::exceptions::PyValueError::new_err(format!("{arg}: expected 7 numbers"))
    })?;
    let g = Gains::try_from(v)
        .map_err(|m| pyo3::exceptions::PyValueError::new_err(format!("{arg}: {m}")))?;
    g.validate(arg).map_err(config_err)?;
    Ok(g)
}

/// Refuse, before serde sees it, anything in a problem dict that is not plain data of the
/// schema's kinds: dicts with string keys, lists or tuples, str, int, float, None. Bools
/// (`True` is an int to Python, not a number to the schema), complex numbers and other objects
/// are type errors naming their place; nesting and size are limited ([`MAX_NESTING_DEPTH`],
/// [`MAX_DOCUMENT_NODES`]).
fn check_plain(v: &Bound<'_, PyAny>, path: &str, depth: usize, nodes: &mut usize) -> PyResult<()> {
    let here = || {
        if path.is_empty() {
            "(document)".to_string()
        } else {
            path.to_string()
        }
    };
    *nodes += 1;
    if *nodes > MAX_DOCUMENT_NODES {
        return Err(PyValueError::new_err(format!(
            "(document): more than {MAX_DOCUMENT_NODES} values, larger than a problem may be"
        )));
    }
    if depth > MAX_NESTING_DEPTH {
        return Err(PyValueError::new_err(format!(
            "{}: nested more than {MAX_NESTING_DEPTH} deep",
            here()
        )));
    }
    if v.is_instance_of::<PyBool>() {
        return Err(PyTypeError::new_err(format!(
            "{}: expected a number, got a bool ({})",
            here(),
            v.repr()?
        )));
    }
    if v.is_none()
        || v.is_instance_of::<PyFloat>()
        || v.is_instance_of::<PyInt>()
        || v.is_instance_of::<PyString>()
    {
        return Ok(());
    }
    if let Ok(d) = v.cast::<PyDict>() {
        for (k, item) in d.iter() {
            let key: String = k.extract().map_err(|_| {
                PyTypeError::new_err(format!(
                    "{}: keys must be strings, got {}",
                    here(),
                    k.repr().map(|r| r.to_string()).unwrap_or_default()
                ))
            })?;
            let sub = if path.is_empty() {
                key
            } else {
                format!("{path}.{key}")
            };
            check_plain(&item, &sub, depth + 1, nodes)?;
        }
        return Ok(());
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        for (i, item) in v.try_iter()?.enumerate() {
            check_plain(&item?, &format!("{path}[{i}]"), depth + 1, nodes)?;
        }
        return Ok(());
    }
    // numpy scalars and arrays of real numbers are welcome as numbers and lists.
    if let Ok(kind) = v
        .getattr("dtype")
        .and_then(|d| d.getattr("kind"))
        .and_then(|k| k.extract::<String>())
    {
        if matches!(kind.as_str(), "f" | "i" | "u") {
            return Ok(());
        }
    }
    Err(PyTypeError::new_err(format!(
        "{}: expected a number, a string, a list or a dict, got {} ({})",
        here(),
        v.get_type().name()?,
        v.repr().map(|r| r.to_string()).unwrap_or_default()
    )))
}

#[pymethods]
impl PyProblem {
    /// Parse, validate and plan a YAML (or JSON) document.
    #[staticmethod]
    fn from_yaml(py: Python<'_>, text: &str) -> PyResult<Self> {
        let text = text.to_owned();
        py.detach(|| Problem::from_yaml_str(&text))
            .map(Self::new)
            .map_err(config_err)
    }

    /// Read a problem file.
    #[staticmethod]
    fn from_file(path: PathBuf) -> PyResult<Self> {
        Problem::from_path(path).map(Self::new).map_err(config_err)
    }

    /// A problem from a dict of the same shape as the YAML file.
    #[staticmethod]
    fn from_dict(obj: &Bound<'_, PyAny>) -> PyResult<Self> {
        if !obj.is_instance_of::<PyDict>() {
            return Err(config_err(ConfigError::new(
                "(document)",
                format!("expected a dict, got {}", obj.get_type().name()?),
            )));
        }
        let mut nodes = 0;
        let plain = match check_plain(obj, "", 0, &mut nodes) {
            // Too deep or too large: never hand it to serde.
            Err(e) if !e.is_instance_of::<PyTypeError>(obj.py()) => return Err(e),
            other => other,
        };
        let mut de = pythonize::Depythonizer::from_object(obj);
        let parsed: Result<ProblemConfig, _> = serde_path_to_error::deserialize(&mut de);
        let cfg = match (parsed, plain) {
            // A key the schema does not know is the clearer error (its value's type is moot).
            (Err(e), Err(_)) if e.inner().to_string().contains("unknown field") => {
                return Err(config_err(from_serde_error(
                    &e.path().to_string(),
                    &e.inner().to_string(),
                    None,
                )))
            }
            (_, Err(type_error)) => return Err(type_error),
            (Err(e), Ok(())) => {
                return Err(config_err(from_serde_error(
                    &e.path().to_string(),
                    &e.inner().to_string(),
                    None,
                )))
            }
            (Ok(cfg), Ok(())) => cfg,
        };
        Problem::new(cfg).map(Self::new).map_err(config_err)
    }

    /// The problem as a dict (the YAML schema).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        pythonize::pythonize(py, self.inner.config())
            .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))
    }

    /// The problem as YAML.
    fn to_yaml(&self) -> String {
        self.inner.config().to_yaml()
    }

    /// The problem of the episode with `seed`: itself, or with a `randomize:` section the
    /// task that seed draws.
    fn episode(&self, seed: &Bound<'_, PyAny>) -> PyResult<Self> {
        let seed = super::seed_or_random(Some(seed))?;
        Ok(Self {
            inner: self.inner.try_episode(seed).map_err(config_err)?,
        })
    }

    /// Whether the problem has a `randomize:` section.
    #[getter]
    fn randomized(&self) -> bool {
        self.inner.is_randomized()
    }

    /// The same problem with other gains `[kx, ky, ktheta, kp_r, kp_l, ki_r, ki_l]`.
    fn with_gains(&self, gains: &Bound<'_, PyAny>) -> PyResult<Self> {
        let g = gains_from("gains", gains)?;
        self.inner.with_gains(g).map(Self::new).map_err(config_err)
    }

    /// The same problem with other MPC weights `[position, heading, effort, rate]`: a
    /// convenience for [`with_knobs`](Problem.with_knobs) of an MPC problem (errors name
    /// `mpc_weights`); a `ValueError` unless its controller is MPC.
    fn with_mpc_weights(&self, weights: &Bound<'_, PyAny>) -> PyResult<Self> {
        let v = knob_values("mpc_weights", weights)?;
        self.inner
            .with_mpc_weights(&v)
            .map(Self::new)
            .map_err(config_err)
    }

    /// The control law: `"geometric"` or `"mpc"`.
    #[getter]
    fn controller_type(&self) -> &'static str {
        self.inner.law().name()
    }

    /// What tuning may change, as the law states it: `{"key": "gains" | "mpc_weights",
    /// "field": the schema's field, "names": [...], "values": [...]}`.
    #[getter]
    fn knobs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        pythonize::pythonize(py, &self.inner.law().knobs(self.inner.config()))
            .map_err(|e| PyValueError::new_err(e.to_string()))
    }

    /// What a tuning may change: the law's [`knobs`](Problem.knobs) and, with `filter`, after
    /// them the process noise the estimator's filter assumes (`proc_pos_std`,
    /// `proc_theta_std`); a `ValueError` naming `filter` for dead reckoning.
    #[pyo3(signature = (filter = false))]
    fn tuning_knobs<'py>(&self, py: Python<'py>, filter: bool) -> PyResult<Bound<'py, PyAny>> {
        let k = self.inner.knobs(filter).map_err(config_err)?;
        pythonize::pythonize(py, &k).map_err(|e| PyValueError::new_err(e.to_string()))
    }

    /// The same problem with these values of its [`knobs`](Problem.knobs) (with `filter`, of
    /// its [`tuning_knobs(filter=True)`](Problem.tuning_knobs)), no replanning; a
    /// `ValueError` naming `arg` (default `"knobs"`) for a wrong count or value.
    #[pyo3(signature = (values, arg = "knobs", filter = false))]
    fn with_knobs(&self, values: &Bound<'_, PyAny>, arg: &str, filter: bool) -> PyResult<Self> {
        let v = knob_values(arg, values)?;
        self.inner
            .with_tuned(&v, arg, filter)
            .map(Self::new)
            .map_err(config_err)
    }

    /// The wheel speeds `(u_r, u_l)` (rad/s) of body speeds `v` (m/s) and `omega` (rad/s) as
    /// the controller's model has them: `(v +- omega L / 2) / r` with the estimator's wheel
    /// radius and base (for logs that record body speeds, such as a ROS `Twist`).
    fn model_wheel_speeds(&self, v: f64, omega: f64) -> (f64, f64) {
        let e = &self.inner.config().estimator;
        let w = crate::model::robot::wheel_speeds(v, omega, 1.0 / e.wheel_radius, e.base_diameter);
        (w.r, w.l)
    }

    /// Whether the law has exact derivatives (sensitivities, the gradient tuner): the
    /// geometric law has; MPC has not.
    #[getter]
    fn differentiable(&self) -> bool {
        self.inner.law().is_differentiable()
    }

    /// MPC's weights `[position, heading, effort, rate]`, or `None` for the geometric law: a
    /// convenience for the [`knobs`](Problem.knobs)' values of an MPC problem.
    #[getter]
    fn mpc_weights(&self) -> Option<Vec<f64>> {
        let p = &self.inner;
        p.mpc().map(|_| p.law().knobs(p.config()).values)
    }

    /// Ticks per episode, `round(sim_time / time_step) + 1`.
    #[getter]
    fn n_ticks(&self) -> usize {
        self.inner.n_ticks()
    }
    #[getter]
    fn dt(&self) -> f64 {
        self.inner.dt()
    }
    #[getter]
    fn sim_time(&self) -> f64 {
        self.inner.config().sim_time
    }
    /// The controller gains `[kx, ky, ktheta, kp_r, kp_l, ki_r, ki_l]`.
    #[getter]
    fn gains(&self) -> [f64; 7] {
        self.inner.gains().to_array()
    }
    #[getter]
    fn max_wheel_speed(&self) -> f64 {
        self.inner.config().robot.max_wheel_speed
    }
    /// The sensors' true noise `{noise_pos, noise_angle, enc_angle_noise}`: a `sensors:`
    /// section's, and the estimator's where it gives none.
    #[getter]
    fn sensor_noise<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = crate::analysis::identify::Sensors::true_of(&self.inner);
        let d = PyDict::new(py);
        d.set_item("noise_pos", s.noise_pos)?;
        d.set_item("noise_angle", s.noise_angle)?;
        d.set_item("enc_angle_noise", s.enc_angle_noise)?;
        Ok(d)
    }
    /// Collision radius of the robot, `base_diameter / 2`.
    #[getter]
    fn robot_radius(&self) -> f64 {
        self.inner.robot_radius()
    }

    /// What the reference asks of the robot against what it can do: a dict of `ref_speed`,
    /// `robot_speed` (m/s), `ref_wheel_speed`, `max_wheel_speed` (rad/s), `heading_step` (the
    /// largest heading change between two reference samples, rad), `heading_step_time` (s),
    /// `heading_step_limit` (`2 r u_max / L dt`, rad), and the verdicts `too_fast`,
    /// `turns_too_fast`.
    fn feasibility<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let f = self.inner.feasibility();
        let d = pythonize::pythonize(py, &f)
            .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))?
            .cast_into::<PyDict>()?;
        d.set_item("too_fast", f.too_fast())?;
        d.set_item("turns_too_fast", f.turns_too_fast())?;
        Ok(d)
    }

    /// The planner's samples, one per `t = k dt` up to `planner.time`: a dict of arrays
    /// `t, x, y, theta, vx, vy, v, omega, kappa, ax, ay`, and `ur, ul`, the wheel speeds they
    /// need of the true robot (its wheel radius and base, rad/s).
    fn reference<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = self.inner.reference().samples();
        let dt = self.inner.dt();
        let d = PyDict::new(py);
        let col = |f: &dyn Fn(usize) -> f64| (0..s.len()).map(f).collect::<Vec<f64>>();
        d.set_item("t", PyArray1::from_vec(py, col(&|i| i as f64 * dt)))?;
        d.set_item("x", PyArray1::from_vec(py, col(&|i| s[i].x)))?;
        d.set_item("y", PyArray1::from_vec(py, col(&|i| s[i].y)))?;
        d.set_item("theta", PyArray1::from_vec(py, col(&|i| s[i].theta)))?;
        d.set_item("vx", PyArray1::from_vec(py, col(&|i| s[i].vx)))?;
        d.set_item("vy", PyArray1::from_vec(py, col(&|i| s[i].vy)))?;
        d.set_item("v", PyArray1::from_vec(py, col(&|i| s[i].v)))?;
        d.set_item("omega", PyArray1::from_vec(py, col(&|i| s[i].omega)))?;
        d.set_item("kappa", PyArray1::from_vec(py, col(&|i| s[i].kappa)))?;
        d.set_item("ax", PyArray1::from_vec(py, col(&|i| s[i].ax)))?;
        d.set_item("ay", PyArray1::from_vec(py, col(&|i| s[i].ay)))?;
        let wheels = self.inner.reference_wheel_speeds();
        d.set_item(
            "ur",
            PyArray1::from_vec(py, wheels.iter().map(|w| w.r).collect()),
        )?;
        d.set_item(
            "ul",
            PyArray1::from_vec(py, wheels.iter().map(|w| w.l).collect()),
        )?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        let c = self.inner.config();
        format!(
            "Problem(sim_time={}, time_step={}, waypoints={}, estimator={:?}, obstacles={})",
            c.sim_time,
            c.time_step,
            c.planner.waypoints.len(),
            c.estimator.kind,
            c.environment.obstacles.len()
        )
    }

    fn __eq__(&self, other: &Self) -> bool {
        self.inner.config() == other.inner.config()
    }
}

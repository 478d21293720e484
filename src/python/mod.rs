//! pyo3 bindings, the extension module `diffsim_env._core`: conversions, errors and numpy
//! arrays only. Every equation lives in the Rust core; every error becomes a Python exception
//! that names the argument or field (`ValueError`), never a panic.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{channel, RecvTimeoutError};
use std::time::Duration;

use numpy::PyArrayMethods;
use pyo3::exceptions::PyTypeError;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{
    PyBool, PyByteArray, PyBytes, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple,
};

mod analysis;
mod batch;
mod env;
mod onboard;
mod problem;
mod sim;

use crate::error::ConfigError;
use crate::metrics::{EpisodeMetrics, METRIC_NAMES};
use crate::rl::env::EnvError;
use crate::sim::SimError;

pub(crate) fn config_err(e: ConfigError) -> PyErr {
    PyValueError::new_err(e.to_string())
}

pub(crate) fn env_err(e: EnvError) -> PyErr {
    if e.arg == "step" {
        PyRuntimeError::new_err(e.to_string())
    } else {
        PyValueError::new_err(e.to_string())
    }
}

pub(crate) fn sim_err(e: SimError) -> PyErr {
    match e {
        SimError::Done(_) => PyRuntimeError::new_err(e.to_string()),
        SimError::NonFiniteCommand(..) => PyValueError::new_err(format!("wheel_cmd: {e}")),
        SimError::LogTooLong(_) => PyValueError::new_err(e.to_string()),
    }
}

/// `n` real numbers named `arg` (a sequence or a 1-D array): a `TypeError` for what is not a
/// sequence of real numbers (naming the item that is not), a `ValueError` for the wrong count
/// or a non-finite value.
pub(crate) fn reals<const N: usize>(
    arg: &str,
    obj: &Bound<'_, PyAny>,
    what: &str,
) -> PyResult<[f64; N]> {
    let finite = |a: [f64; N]| -> PyResult<[f64; N]> {
        match a.iter().find(|x| !x.is_finite()) {
            Some(x) => Err(PyValueError::new_err(format!(
                "{arg}: must be finite, got {x}"
            ))),
            None => Ok(a),
        }
    };
    // The common cases first, without the general checks' attribute look-ups: a tuple or a
    // list of N Python floats (or ints, not bools), a 1-D float64 array of N.
    let quick = |items: &mut dyn Iterator<Item = Bound<'_, PyAny>>| -> Option<[f64; N]> {
        let mut a = [0.0; N];
        for (i, v) in items.enumerate() {
            if !(v.is_exact_instance_of::<PyFloat>() || v.is_exact_instance_of::<PyInt>()) {
                return None;
            }
            a[i] = v.extract::<f64>().ok()?;
        }
        Some(a)
    };
    let fast = if let Ok(t) = obj.cast::<PyTuple>() {
        (t.len() == N).then(|| quick(&mut t.iter())).flatten()
    } else if let Ok(l) = obj.cast::<PyList>() {
        (l.len() == N).then(|| quick(&mut l.iter())).flatten()
    } else if let Ok(arr) = obj.cast::<numpy::PyArray1<f64>>() {
        let ro = arr.readonly();
        ro.as_slice()
            .ok()
            .and_then(|s| <[f64; N]>::try_from(s).ok())
    } else {
        None
    };
    if let Some(a) = fast {
        return finite(a);
    }
    let expected = |got: String| {
        PyTypeError::new_err(format!("{arg}: expected {N} numbers {what}, got {got}"))
    };
    if obj.is_instance_of::<PyString>() {
        return Err(expected("a string".into()));
    }
    if obj.is_instance_of::<PyBytes>() || obj.is_instance_of::<PyByteArray>() {
        return Err(expected("bytes".into()));
    }
    problem::reject_non_real(arg, obj)?;
    let Ok(v) = obj.extract::<Vec<f64>>() else {
        // Name the item that is not a number, if it is a sequence.
        if let Ok(items) = obj.try_iter() {
            for (i, item) in items.take(64).enumerate() {
                let item = item?;
                if item.extract::<f64>().is_err() {
                    return Err(PyTypeError::new_err(format!(
                        "{arg}[{i}]: expected a real number, got {}",
                        item.repr()?
                    )));
                }
            }
        }
        return Err(expected(
            obj.get_type().name().map_or("?".into(), |n| n.to_string()),
        ));
    };
    let a: [f64; N] = v.as_slice().try_into().map_err(|_| {
        PyValueError::new_err(format!(
            "{arg}: expected {N} numbers {what}, got {}",
            v.len()
        ))
    })?;
    finite(a)
}

/// A flag named `arg`: a bool (or numpy's), else a `TypeError` naming it.
pub(crate) fn flag(arg: &str, obj: &Bound<'_, PyAny>) -> PyResult<bool> {
    if obj.is_instance_of::<PyBool>()
        || obj
            .get_type()
            .name()
            .is_ok_and(|n| n == "bool" || n == "bool_")
    {
        return obj.is_truthy();
    }
    Err(PyTypeError::new_err(format!(
        "{arg}: expected True or False, got {}",
        obj.repr()?
    )))
}

/// A log as a dict of 1-D float64 arrays, one per column of `names`.
pub(crate) fn columns_dict<'py, const N: usize>(
    py: Python<'py>,
    names: &[&str],
    rows: &[[f64; N]],
) -> PyResult<Bound<'py, PyDict>> {
    debug_assert_eq!(names.len(), N);
    let d = PyDict::new(py);
    for (j, name) in names.iter().enumerate() {
        let col: Vec<f64> = rows.iter().map(|r| r[j]).collect();
        d.set_item(*name, numpy::PyArray1::from_vec(py, col))?;
    }
    Ok(d)
}

/// Poses `(x, y, th)` as an `(N, 3)` float64 array.
pub(crate) fn poses_array<'py>(
    py: Python<'py>,
    poses: &[[f64; 3]],
) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
    use numpy::PyArrayMethods;
    let flat: Vec<f64> = poses.iter().flatten().copied().collect();
    numpy::PyArray1::from_vec(py, flat).reshape([poses.len(), 3])
}

/// How often a long call looks at Python's signals (Ctrl-C).
pub(crate) const SIGNAL_POLL: Duration = Duration::from_millis(20);

/// Run `work` on a thread of its own with the GIL released, looking at Python's signals every
/// [`SIGNAL_POLL`]. On a signal whose handler raises (Ctrl-C: `KeyboardInterrupt`), set
/// `cancel`, wait for `work` to see it and stop, and return that exception. A panic in `work`
/// becomes a `RuntimeError`, never a crash.
pub(crate) fn interruptible<T: Send>(
    py: Python<'_>,
    cancel: &AtomicBool,
    work: impl FnOnce() -> T + Send,
) -> PyResult<T> {
    std::thread::scope(|scope| {
        let (tx, rx) = channel::<()>();
        let handle = scope.spawn(move || {
            let out = work();
            let _ = tx.send(());
            out
        });
        let mut rx = Some(rx);
        loop {
            let (finished, back) = py.detach(move || {
                let rx = rx.take().expect("the receiver is handed back");
                let finished = match rx.recv_timeout(SIGNAL_POLL) {
                    Ok(()) | Err(RecvTimeoutError::Disconnected) => true,
                    Err(RecvTimeoutError::Timeout) => false,
                };
                (finished, rx)
            });
            rx = Some(back);
            if finished {
                break;
            }
            if let Err(e) = py.check_signals() {
                cancel.store(true, Ordering::Relaxed);
                let _ = py.detach(|| handle.join());
                return Err(e);
            }
        }
        py.detach(|| handle.join())
            .map_err(|_| PyRuntimeError::new_err("internal error: a worker thread panicked"))
    })
}

/// Episode metrics as a dict, by their serde form (`collided` a bool, `ticks` an int).
pub(crate) fn metrics_dict<'py>(
    py: Python<'py>,
    m: &EpisodeMetrics,
) -> PyResult<Bound<'py, PyDict>> {
    Ok(pythonize::pythonize(py, m)
        .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))?
        .cast_into::<PyDict>()?)
}

/// A seed from Python: a non-negative integer below 2**64, or None for a random one.
pub(crate) fn seed_or_random(seed: Option<&Bound<'_, PyAny>>) -> PyResult<u64> {
    match seed {
        None => Ok(rand::random()),
        Some(s) if s.is_none() => Ok(rand::random()),
        Some(s) => {
            if s.is_instance_of::<pyo3::types::PyBool>() {
                return Err(PyValueError::new_err(
                    "seed: must be an integer, got a bool",
                ));
            }
            s.extract::<u64>().map_err(|_| {
                PyValueError::new_err(format!(
                    "seed: must be an integer in [0, 2**64), got {}",
                    s.repr()
                        .map(|r| r.to_string())
                        .unwrap_or_else(|_| "?".into())
                ))
            })
        }
    }
}

/// Names of the logged signals, in log order.
#[pyfunction]
fn signals() -> Vec<&'static str> {
    crate::sim::SIGNALS.to_vec()
}

/// Names of the seven controller gains, in list order.
#[pyfunction]
fn gain_names() -> Vec<&'static str> {
    crate::config::GAIN_NAMES.to_vec()
}

/// Names of MPC's four weights, in list order.
#[pyfunction]
fn mpc_weight_names() -> Vec<&'static str> {
    crate::control::mpc::WEIGHT_NAMES.to_vec()
}

/// Names of the filter's knobs (`estimator.*`) that tuning may add after a law's
/// (`Problem.tuning_knobs(filter=True)`): the process noise it assumes.
#[pyfunction]
fn filter_knob_names() -> Vec<&'static str> {
    crate::problem::FILTER_KNOB_NAMES.to_vec()
}

/// Angles wrapped to `[-pi, pi)` as the core wraps them (element-wise; NaN stays NaN).
#[pyfunction]
fn wrap_angle<'py>(
    py: Python<'py>,
    a: numpy::PyReadonlyArrayDyn<'py, f64>,
) -> Bound<'py, numpy::PyArrayDyn<f64>> {
    numpy::PyArrayDyn::from_owned_array(py, a.as_array().mapv(crate::math::wrap_angle))
}

/// Names of the episode metrics.
#[pyfunction]
fn metric_names() -> Vec<&'static str> {
    METRIC_NAMES.to_vec()
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<problem::PyProblem>()?;
    m.add_class::<sim::PySim>()?;
    m.add_class::<onboard::PyOnboard>()?;
    m.add_function(wrap_pyfunction!(onboard::onboard_signals, m)?)?;
    m.add_class::<env::PyEnvCore>()?;
    m.add_class::<batch::PyBatch>()?;
    m.add_function(wrap_pyfunction!(batch::batch_rollout, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::sensitivities, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::identify, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::design_rank, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::sensitivity_parameters, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::identify_parameter_ranges, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::identify_parameters, m)?)?;
    m.add_function(wrap_pyfunction!(analysis::parameter_registry, m)?)?;
    m.add_function(wrap_pyfunction!(signals, m)?)?;
    m.add_function(wrap_pyfunction!(metric_names, m)?)?;
    m.add_function(wrap_pyfunction!(gain_names, m)?)?;
    m.add_function(wrap_pyfunction!(mpc_weight_names, m)?)?;
    m.add_function(wrap_pyfunction!(wrap_angle, m)?)?;
    m.add_function(wrap_pyfunction!(filter_knob_names, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("MAX_ENVS", crate::rl::batch::MAX_ENVS)?;
    m.add("MAX_EXPERIMENT_TICKS", crate::limits::MAX_EXPERIMENT_TICKS)?;
    m.add(
        "MIN_MEASURED_TICKS",
        crate::analysis::identify::MIN_MEASURED_TICKS,
    )?;
    m.add("MAX_ROLLOUT_EPISODES", crate::limits::MAX_ROLLOUT_EPISODES)?;
    // rust-numpy imports NumPy's C API (running Python code) at its first use and panics if
    // that import fails; a Ctrl-C landing there, at the first array argument of a process,
    // was a panic instead of a KeyboardInterrupt. Import it here, while the module loads.
    // Without NumPy (a declared dependency) that is an ImportError, not a panic.
    m.py().import("numpy")?;
    numpy::PyArray1::<f64>::zeros(m.py(), [0], false);
    Ok(())
}

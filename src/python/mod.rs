//! pyo3 bindings, the extension module `diffsim_env._core`: conversions, errors and numpy
//! arrays only. Every equation lives in the Rust core; every error becomes a Python exception
//! that names the argument or field (`ValueError`), never a panic.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{channel, RecvTimeoutError};
use std::time::Duration;

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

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

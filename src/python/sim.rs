//! `Sim`: one simulation stepped from Python.

use numpy::PyArray2;
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::problem::{gains_from, PyProblem};
use super::{config_err, metrics_dict, seed_or_random, sim_err};
use crate::math::Pose;
use crate::sim::check_episode;
use crate::sim::{Command, Sim, TickRecord, SIGNALS};
use crate::Wheels;

#[pyclass(name = "Sim", module = "diffsim_env._core")]
pub struct PySim {
    sim: Sim,
    /// False after a reset whose randomized task could not be drawn.
    ready: bool,
}

/// Ticks `run()` takes between two looks at Python's signals (about 10 ms).
const RUN_SLICE: usize = 100_000;

fn pose_tuple(p: Pose) -> (f64, f64, f64) {
    (p.x, p.y, p.theta)
}

fn record_dict<'py>(py: Python<'py>, rec: &TickRecord) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (name, v) in SIGNALS.iter().zip(rec.values()) {
        d.set_item(*name, v)?;
    }
    Ok(d)
}

/// A reference sample as a dict.
pub(crate) fn reference_dict<'py>(
    py: Python<'py>,
    r: &crate::model::planner::RefSample,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    for (name, v) in [
        ("x", r.x),
        ("y", r.y),
        ("theta", r.theta),
        ("vx", r.vx),
        ("vy", r.vy),
        ("v", r.v),
        ("omega", r.omega),
        ("ax", r.ax),
        ("ay", r.ay),
    ] {
        d.set_item(name, v)?;
    }
    Ok(d)
}

/// Two finite wheel speeds.
fn wheels_from(cmd: &Bound<'_, PyAny>) -> PyResult<Wheels> {
    let [r, l] = super::reals::<2>("wheel_cmd", cmd, "(u_r, u_l) in rad/s")?;
    Ok(Wheels::new(r, l))
}

/// A log as a dict of 1-D float64 arrays, one per signal.
pub(crate) fn log_dict<'py>(py: Python<'py>, log: &[TickRecord]) -> PyResult<Bound<'py, PyDict>> {
    let rows: Vec<_> = log.iter().map(TickRecord::values).collect();
    super::columns_dict(py, &SIGNALS, &rows)
}

impl PySim {
    fn check_ready(&self) -> PyResult<()> {
        if self.ready {
            Ok(())
        } else {
            Err(PyRuntimeError::new_err(
                "the last reset failed (its randomized task could not be drawn); reset with \
                 another seed",
            ))
        }
    }
}

#[pymethods]
impl PySim {
    #[new]
    #[pyo3(signature = (problem, seed=None, log=true))]
    fn new(problem: &PyProblem, seed: Option<&Bound<'_, PyAny>>, log: bool) -> PyResult<Self> {
        let mut sim = Sim::new(problem.inner.clone(), seed_or_random(seed)?);
        check_episode(&sim).map_err(config_err)?;
        if log {
            sim.enable_log().map_err(sim_err)?;
        }
        Ok(Self { sim, ready: true })
    }

    /// Back to tick 0 with a new seed (None: random); keeps the gains.
    #[pyo3(signature = (seed=None))]
    fn reset(&mut self, seed: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        let seed = seed_or_random(seed)?;
        self.ready = false;
        self.sim.reset(seed);
        check_episode(&self.sim).map_err(config_err)?;
        self.ready = true;
        Ok(())
    }

    /// Advance one tick; `wheel_cmd=(u_r, u_l)` replaces the controller (or, with
    /// `residual=True`, is added to it). Returns the tick's record.
    #[pyo3(signature = (wheel_cmd=None, residual=false))]
    fn tick<'py>(
        &mut self,
        py: Python<'py>,
        wheel_cmd: Option<&Bound<'py, PyAny>>,
        residual: bool,
    ) -> PyResult<Bound<'py, PyDict>> {
        let command = match wheel_cmd {
            Some(c) if !c.is_none() => {
                let w = wheels_from(c)?;
                if residual {
                    Command::Residual(w)
                } else {
                    Command::Wheels(w)
                }
            }
            _ => Command::Controller,
        };
        self.check_ready()?;
        let rec = *self.sim.tick(command).map_err(sim_err)?;
        record_dict(py, &rec)
    }

    /// Run with the controller to the end; returns the metrics. Ctrl-C stops it within a
    /// fraction of a second (`KeyboardInterrupt`; the simulation stays where it stopped).
    fn run<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        self.check_ready()?;
        let sim = &mut self.sim;
        // Sim::run in slices, with the GIL released for each and the signals looked at
        // between them.
        while !sim.done() {
            py.detach(|| {
                if sim.is_logging() {
                    for _ in 0..RUN_SLICE {
                        if sim.done() {
                            break;
                        }
                        sim.advance::<true>(Command::Controller);
                    }
                } else {
                    for _ in 0..RUN_SLICE {
                        if sim.done() {
                            break;
                        }
                        sim.advance::<false>(Command::Controller);
                    }
                }
            });
            py.check_signals()?;
        }
        let m = sim.metrics();
        if !m.values().iter().all(|v| v.is_finite()) {
            return Err(PyRuntimeError::new_err(format!(
                "the simulation diverged: {m:?} (please report this problem: its values are \
                 within the documented ranges)"
            )));
        }
        metrics_dict(py, &m)
    }

    /// Use other gains `[kx, ky, ktheta, kp_r, kp_l, ki_r, ki_l]` from the next tick on.
    fn set_gains(&mut self, gains: &Bound<'_, PyAny>) -> PyResult<()> {
        let g = gains_from("gains", gains)?;
        self.sim.set_gains(g).map_err(config_err)
    }

    /// Every signal of every tick since the start: a dict of 1-D float64 arrays.
    fn log<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        log_dict(py, self.sim.log().map_err(sim_err)?)
    }

    /// Metrics of the ticks so far.
    fn metrics<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        metrics_dict(py, &self.sim.metrics())
    }

    #[getter]
    fn t(&self) -> f64 {
        self.sim.t()
    }
    #[getter]
    fn k(&self) -> usize {
        self.sim.k()
    }
    #[getter]
    fn done(&self) -> bool {
        self.sim.done()
    }
    #[getter]
    fn seed(&self) -> u64 {
        self.sim.seed()
    }
    #[getter]
    fn n_ticks(&self) -> usize {
        self.sim.problem().n_ticks()
    }
    #[getter]
    fn pose(&self) -> (f64, f64, f64) {
        pose_tuple(self.sim.pose())
    }
    #[getter]
    fn estimate(&self) -> (f64, f64, f64) {
        pose_tuple(self.sim.estimate())
    }
    #[getter]
    fn gains(&self) -> [f64; 7] {
        self.sim.gains().to_array()
    }
    /// MPC's predicted poses after 1..N ticks from its last used solve, shape `(N, 3)`
    /// (`(0, 3)` for the geometric law).
    #[getter]
    fn mpc_prediction<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        super::poses_array(py, self.sim.prediction())
    }
    /// The reference sample of the next tick.
    #[getter]
    fn reference<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        reference_dict(py, self.sim.reference())
    }
    #[getter]
    fn problem(&self) -> PyProblem {
        PyProblem {
            inner: self.sim.problem().clone(),
        }
    }
}

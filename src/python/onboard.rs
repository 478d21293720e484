//! `Onboard`: the onboard stack (filter, reference, law, and a policy's view) stepped on a
//! robot's readings from Python.

use std::sync::Arc;

use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::env::{build_spec, with_action};
use super::problem::{gains_from, PyProblem};
use super::{config_err, flag, reals};
use crate::control::Command;
use crate::math::{Pose, Wheels};
use crate::onboard::{
    onboard_signals as signal_names, Onboard, OnboardError, OnboardRecord, Readings,
};
use crate::rl::env::EnvSpec;

/// Most steps a log keeps (about 300 bytes each).
const MAX_ONBOARD_LOG: usize = crate::sim::MAX_LOG_TICKS;

fn onboard_err(e: OnboardError) -> PyErr {
    match e {
        OnboardError::NonFinite(..) => PyValueError::new_err(e.to_string()),
        OnboardError::Done(_) | OnboardError::Order(_) => PyRuntimeError::new_err(e.to_string()),
    }
}

fn readings_from(
    encoders: &Bound<'_, PyAny>,
    measurement: Option<&Bound<'_, PyAny>>,
) -> PyResult<Readings> {
    let [r, l] = reals::<2>("encoders", encoders, "(ur_hat, ul_hat) in rad/s")?;
    let pose = match measurement {
        Some(m) if !m.is_none() => {
            let [x, y, th] = reals::<3>("measurement", m, "(x, y, theta) or None")?;
            Some(Pose::new(x, y, th))
        }
        _ => None,
    };
    Ok(Readings {
        encoders: Wheels::new(r, l),
        pose,
    })
}

fn command_from(
    wheel_cmd: Option<&Bound<'_, PyAny>>,
    residual: Option<&Bound<'_, PyAny>>,
) -> PyResult<Command> {
    let residual = match residual {
        Some(r) => flag("residual", r)?,
        None => false,
    };
    Ok(match wheel_cmd {
        Some(c) if !c.is_none() => {
            let [r, l] = reals::<2>("wheel_cmd", c, "(u_r, u_l) in rad/s")?;
            let w = Wheels::new(r, l);
            if residual {
                Command::Residual(w)
            } else {
                Command::Wheels(w)
            }
        }
        _ if residual => {
            return Err(PyValueError::new_err(
                "residual: True needs a wheel_cmd (the offset added to the law's command)",
            ))
        }
        _ => Command::Controller,
    })
}

/// A policy's environment on board: its spec, the gain observation's logarithms, and the
/// command its last action holds.
struct PolicyView {
    spec: Arc<EnvSpec>,
    gain_logs: [[f64; 2]; 7],
    held: Command,
}

#[pyclass(name = "Onboard", module = "diffsim_env._core")]
pub struct PyOnboard {
    board: Onboard,
    view: Option<PolicyView>,
    /// The current tick's readings, between `sense` and `act`.
    readings: Option<Readings>,
    log: Option<Vec<OnboardRecord>>,
}

impl PyOnboard {
    /// The command of this tick: the caller's, or a policy's held one (then the caller may
    /// give none).
    fn command(&self, command: Command) -> PyResult<Command> {
        match &self.view {
            Some(_) if command != Command::Controller => Err(PyValueError::new_err(
                "wheel_cmd: a policy commands this Onboard; give no wheel_cmd",
            )),
            Some(v) => Ok(v.held),
            None => Ok(command),
        }
    }

    /// The act half with the caller's command parsed.
    fn act_with(&mut self, command: Command) -> PyResult<(f64, f64)> {
        let command = self.command(command)?;
        let c = self.board.act(command).map_err(onboard_err)?;
        let r = self.readings.take().expect("act succeeded, so sense ran");
        if let Some(log) = &mut self.log {
            log.push(self.board.record(&r, c));
        }
        Ok((c.wheels.r, c.wheels.l))
    }

    /// An error naming `arg` when a policy drives: it runs with its training environment's
    /// gains (a gain policy sets its own).
    fn no_policy(&self, arg: &str) -> PyResult<()> {
        match &self.view {
            Some(_) => Err(PyValueError::new_err(format!(
                "{arg}: a policy drives this Onboard with its environment's gains; make an \
                 Onboard of the problem with other knobs instead (problem.with_knobs)"
            ))),
            None => Ok(()),
        }
    }

    fn view(&self) -> PyResult<&PolicyView> {
        self.view.as_ref().ok_or_else(|| {
            PyRuntimeError::new_err("this Onboard was made without an environment kind (kind=...)")
        })
    }
}

#[pymethods]
impl PyOnboard {
    /// The onboard stack of `problem` (one task: a randomized problem is refused). With
    /// `kind` (`"wheels"`, `"residual"`, `"gains"`) and the environment's settings, it also
    /// observes as that environment does and maps its actions (`observation`, `set_action`).
    #[new]
    #[pyo3(signature = (problem, kind=None, log=true, **settings))]
    fn new(
        problem: &PyProblem,
        kind: Option<&str>,
        log: bool,
        settings: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let board = Onboard::new(problem.inner.clone()).map_err(config_err)?;
        let view = match kind {
            Some(kind) => {
                let spec = build_spec(problem, kind, settings)?;
                Some(PolicyView {
                    gain_logs: spec.gain_logs(problem.inner.gains()),
                    spec: Arc::new(spec),
                    held: Command::Controller,
                })
            }
            None => {
                if settings.is_some_and(|d| !d.is_empty()) {
                    return Err(PyValueError::new_err(
                        "settings: environment settings need kind= ('wheels', 'residual' or \
                         'gains')",
                    ));
                }
                None
            }
        };
        let n = board.problem().n_ticks();
        if log && n > MAX_ONBOARD_LOG {
            return Err(PyValueError::new_err(format!(
                "log: {n} ticks is more than a log keeps ({MAX_ONBOARD_LOG}); use log=False"
            )));
        }
        Ok(Self {
            board,
            view,
            readings: None,
            log: log.then(|| Vec::with_capacity(n)),
        })
    }

    /// Back to tick 0 (the filter, the law, a policy's held action and the log); keeps the
    /// gains.
    fn reset(&mut self) {
        self.board.reset();
        self.readings = None;
        if let Some(v) = &mut self.view {
            v.held = Command::Controller;
            self.board.set_valid_gains(self.board.problem().gains());
        }
        if let Some(log) = &mut self.log {
            log.clear();
        }
    }

    /// The first half of a step: this tick's readings, `encoders=(ur_hat, ul_hat)` in rad/s
    /// and `measurement=(x, y, theta)` or None (predict only), and the filter's update.
    #[pyo3(signature = (encoders, measurement=None))]
    fn sense(
        &mut self,
        encoders: &Bound<'_, PyAny>,
        measurement: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let r = readings_from(encoders, measurement)?;
        self.board.sense(&r).map_err(onboard_err)?;
        self.readings = Some(r);
        Ok(())
    }

    /// The second half: the tick's command `(ur_cmd, ul_cmd)`, clipped. `wheel_cmd` replaces
    /// the law (or, with `residual=True`, is added to it); without it, the law's command (or
    /// the one a policy's action holds, `set_action`).
    #[pyo3(signature = (wheel_cmd=None, residual=None))]
    fn act(
        &mut self,
        wheel_cmd: Option<&Bound<'_, PyAny>>,
        residual: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<(f64, f64)> {
        let command = command_from(wheel_cmd, residual)?;
        self.act_with(command)
    }

    /// One step: `sense(encoders, measurement)` then `act(wheel_cmd, residual)`; every
    /// argument is checked before anything is stepped.
    #[pyo3(signature = (encoders, measurement=None, wheel_cmd=None, residual=None))]
    fn step(
        &mut self,
        encoders: &Bound<'_, PyAny>,
        measurement: Option<&Bound<'_, PyAny>>,
        wheel_cmd: Option<&Bound<'_, PyAny>>,
        residual: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<(f64, f64)> {
        let command = command_from(wheel_cmd, residual)?;
        self.command(command)?;
        self.sense(encoders, measurement)?;
        self.act_with(command)
    }

    /// Whether the current tick starts a policy's decision (every `decision_ticks` ticks).
    #[getter]
    fn decision_due(&self) -> PyResult<bool> {
        let v = self.view()?;
        Ok(self.board.k().is_multiple_of(v.spec.decision_ticks))
    }

    /// The environment's observation of the current tick (after `sense`), float32.
    fn observation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let v = self.view()?;
        if self.readings.is_none() {
            return Err(PyRuntimeError::new_err(
                "observation: no readings for this tick yet; sense() comes first",
            ));
        }
        let mut obs = vec![0f32; v.spec.obs_dim()];
        v.spec
            .observe(&self.board, || self.board.preview(), &v.gain_logs, &mut obs);
        Ok(PyArray1::from_vec(py, obs))
    }

    /// A policy's action (`[-1, 1]`, the environment's mapping), held until the next.
    fn set_action(&mut self, action: &Bound<'_, PyAny>) -> PyResult<()> {
        let spec = self.view()?.spec.clone();
        let (command, gains) = with_action(action, spec.action_dim(), |a| {
            Ok(spec.decision(self.board.problem(), a))
        })?;
        if let Some(g) = gains {
            self.board.set_valid_gains(g);
        }
        if let Some(v) = &mut self.view {
            v.held = command;
        }
        Ok(())
    }

    /// Use other gains `[kx, ky, ktheta, kp_r, kp_l, ki_r, ki_l]` from the next tick on.
    fn set_gains(&mut self, gains: &Bound<'_, PyAny>) -> PyResult<()> {
        self.no_policy("gains")?;
        let g = gains_from("gains", gains)?;
        self.board.set_gains(g).map_err(config_err)
    }

    /// Use other values of the law's knobs (`problem.knobs`: the seven gains, or MPC's four
    /// weights) from the next tick on.
    fn set_knobs(&mut self, values: &Bound<'_, PyAny>) -> PyResult<()> {
        self.no_policy("knobs")?;
        let v = super::problem::knob_values("knobs", values)?;
        self.board.set_knobs(&v).map_err(config_err)
    }

    /// The law's knobs now: `{"key", "field", "names", "values"}` (the gains as set, or MPC's
    /// weights).
    #[getter]
    fn knobs<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        pythonize::pythonize(py, &self.board.knobs())
            .map_err(|e| PyValueError::new_err(e.to_string()))
    }

    /// Every step since the start: a dict of 1-D float64 arrays, the columns of
    /// `onboard_signals()`.
    fn log<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let log = self
            .log
            .as_deref()
            .ok_or_else(|| PyRuntimeError::new_err("this Onboard keeps no log (log=False)"))?;
        let rows: Vec<_> = log.iter().map(OnboardRecord::values).collect();
        super::columns_dict(py, &signal_names(), &rows)
    }

    /// The tick the next step takes.
    #[getter]
    fn k(&self) -> usize {
        self.board.k()
    }
    /// The pose the law used at the last step (the start estimate before the first).
    #[getter]
    fn estimate(&self) -> (f64, f64, f64) {
        let e = self.board.estimate();
        (e.x, e.y, e.theta)
    }
    /// The time of the next step, `k dt` (s).
    #[getter]
    fn t(&self) -> f64 {
        self.board.t()
    }
    /// The filter's covariance, 3x3 (NaN for dead reckoning).
    #[getter]
    fn covariance<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let p = self.board.covariance();
        let flat: Vec<f64> = (0..3)
            .flat_map(|i| (0..3).map(move |j| p[(i, j)]))
            .collect();
        PyArray1::from_vec(py, flat).reshape([3, 3])
    }
    /// Whether every tick of the problem has been stepped.
    #[getter]
    fn done(&self) -> bool {
        self.board.done()
    }
    #[getter]
    fn gains(&self) -> [f64; 7] {
        self.board.gains().to_array()
    }
    /// The law's predicted poses after 1..N ticks from its last used solve, shape `(N, 3)`
    /// (`(0, 3)` for a law that does not predict).
    #[getter]
    fn prediction<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        super::poses_array(py, self.board.law_state().prediction())
    }
    /// The reference sample of the next step (of the current one between `sense` and `act`).
    #[getter]
    fn reference<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        super::sim::reference_dict(py, self.board.reference())
    }
    #[getter]
    fn problem(&self) -> PyProblem {
        PyProblem {
            inner: self.board.problem().clone(),
        }
    }
    /// The environment kind this Onboard observes and acts for (None without one).
    #[getter]
    fn kind(&self) -> Option<&'static str> {
        self.view.as_ref().map(|v| v.spec.kind.name())
    }
    #[getter]
    fn decision_ticks(&self) -> PyResult<usize> {
        Ok(self.view()?.spec.decision_ticks)
    }
    #[getter]
    fn obs_dim(&self) -> PyResult<usize> {
        Ok(self.view()?.spec.obs_dim())
    }
    #[getter]
    fn action_dim(&self) -> PyResult<usize> {
        Ok(self.view()?.spec.action_dim())
    }
}

/// The columns of an onboard log.
#[pyfunction]
pub(crate) fn onboard_signals() -> Vec<&'static str> {
    signal_names()
}

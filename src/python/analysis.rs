//! Derivatives, identification and experiment design: `sensitivities`, `identify`,
//! `design_rank` (conversions only; the mathematics is in `crate::analysis::sensitivity`,
//! `crate::analysis::identify` and `crate::analysis::design`).

use std::sync::Arc;

use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use std::sync::atomic::AtomicBool;

use super::problem::{gains_from, PyProblem};
use super::{config_err, interruptible};
use crate::analysis::check::{check as model_check, CheckOptions, ModelCheck};
use crate::analysis::design::{rank_cancellable, track_candidate, Criterion, Prior};
use crate::analysis::identify::{
    check_experiment_problem, check_params, evaluate_cancellable, fit_cancellable, robot_model,
    Experiment, FitOptions, IdParam, Sensors, DEFAULT_MAX_DELAY,
};
use crate::analysis::sensitivity::{
    sensitivities as run_sens, EpisodeSensitivity, SensitivityRequest, MAX_SEEDS,
    MAX_TRAJECTORY_VALUES, MAX_WORK, SENS_METRICS,
};
use crate::math::{Pose, Wheels};
use crate::model::params::Param;
use crate::problem::Problem;

/// Seeds of one bounded unit of a `sensitivities` call: between two units, Ctrl-C is looked
/// at (each seed's episode is independent, so the units' results are the whole call's).
const SENS_CHUNK: usize = 32;

/// Whether the whole call is within the core's limits (seeds, work, trajectory values), so
/// that it may run in units; otherwise it runs in one call, which reports the limit.
fn within_limits(p: &Arc<Problem>, req: &SensitivityRequest, seeds: &[u64]) -> bool {
    if seeds.len() > MAX_SEEDS {
        return false;
    }
    let longest = if p.is_randomized() {
        let mut longest = 0;
        for &s in seeds {
            match p.try_episode(s) {
                Ok(ep) => longest = longest.max(ep.n_ticks()),
                Err(_) => return false,
            }
        }
        longest
    } else {
        p.n_ticks()
    };
    let work = seeds.len().saturating_mul(longest);
    work <= MAX_WORK
        && !(req.trajectories && work.saturating_mul(3 * req.params.len()) > MAX_TRAJECTORY_VALUES)
}

/// `run_sens` answering Ctrl-C between units of [`SENS_CHUNK`] seeds.
fn sensitivities_interruptible(
    py: Python<'_>,
    p: &Arc<Problem>,
    req: &SensitivityRequest,
    seeds: &[u64],
) -> PyResult<Vec<EpisodeSensitivity>> {
    if seeds.len() <= SENS_CHUNK || !within_limits(p, req, seeds) {
        return py.detach(|| run_sens(p, req, seeds)).map_err(config_err);
    }
    let cancel = AtomicBool::new(false);
    interruptible(py, &cancel, || {
        let mut out = Vec::with_capacity(seeds.len());
        for (i, chunk) in seeds.chunks(SENS_CHUNK).enumerate() {
            if cancel.load(std::sync::atomic::Ordering::Relaxed) {
                break;
            }
            // A unit's errors name its seeds by their place in the whole call.
            out.extend(run_sens(p, req, chunk).map_err(|e| renumber(e, i * SENS_CHUNK))?);
        }
        Ok(out)
    })?
    .map_err(config_err)
}

/// `seeds[j]` of a unit as `seeds[offset + j]` of the whole call.
fn renumber(e: crate::error::ConfigError, offset: usize) -> crate::error::ConfigError {
    match e
        .field
        .strip_prefix("seeds[")
        .and_then(|r| r.strip_suffix(']'))
        .and_then(|j| j.parse::<usize>().ok())
    {
        Some(j) => crate::error::ConfigError::new(format!("seeds[{}]", offset + j), e.message),
        None => e,
    }
}

/// The parameter registry: every field that can be differentiated or identified, as dicts of
/// `name`, `section`, `fields` (where it is written), `range` (the schema's) and `moves` (the
/// sensitivity parameters it moves).
#[pyfunction]
pub fn parameter_registry<'py>(py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
    pythonize::pythonize(py, &crate::model::params::FIELDS[..])
        .map_err(|e| pyo3::exceptions::PyRuntimeError::new_err(e.to_string()))
}

/// The names `sensitivities` differentiates by.
#[pyfunction]
pub fn sensitivity_parameters() -> Vec<&'static str> {
    Param::NAMES.to_vec()
}

/// The names `identify` estimates, and its default set.
#[pyfunction]
pub fn identify_parameters() -> (Vec<&'static str>, Vec<&'static str>) {
    (
        IdParam::NAMES.to_vec(),
        IdParam::DEFAULT.iter().map(|p| p.name()).collect(),
    )
}

/// Each identifiable parameter's range in the problem schema, by name.
#[pyfunction]
pub fn identify_parameter_ranges() -> Vec<(&'static str, (f64, f64))> {
    IdParam::ALL
        .iter()
        .map(|p| (p.name(), p.schema_range()))
        .collect()
}

/// A result dict that starts with the names of its `params`.
fn named_result<'py>(
    py: Python<'py>,
    params: impl Iterator<Item = &'static str>,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("params", params.collect::<Vec<_>>())?;
    Ok(d)
}

fn seeds_vec(seeds: &PyReadonlyArray1<'_, u64>) -> PyResult<Vec<u64>> {
    let s = seeds
        .as_slice()
        .map_err(|_| PyValueError::new_err("seeds: must be contiguous"))?;
    if s.is_empty() {
        return Err(PyValueError::new_err("seeds: needs at least one seed"));
    }
    Ok(s.to_vec())
}

/// Values and exact Jacobians of the episode metrics (and, with `trajectories`, of the pose
/// after every tick) with respect to the named parameters, for every seed.
#[pyfunction]
#[pyo3(signature = (problem, params, seeds, gains=None, trajectories=false))]
pub fn sensitivities<'py>(
    py: Python<'py>,
    problem: &PyProblem,
    params: Vec<String>,
    seeds: PyReadonlyArray1<'py, u64>,
    gains: Option<&Bound<'py, PyAny>>,
    trajectories: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let params: Vec<Param> = params
        .iter()
        .map(|n| Param::parse(n))
        .collect::<Result<_, _>>()
        .map_err(config_err)?;
    let gains = match gains {
        Some(g) if !g.is_none() => Some(gains_from("gains", g)?),
        _ => None,
    };
    let seeds = seeds_vec(&seeds)?;
    let req = SensitivityRequest {
        params: params.clone(),
        gains,
        trajectories,
    };
    let p = problem.inner.clone();
    let out = sensitivities_interruptible(py, &p, &req, &seeds)?;
    let (s, np) = (seeds.len(), params.len());
    let d = named_result(py, params.iter().map(|p| p.name()))?;
    d.set_item("metric_names", SENS_METRICS.to_vec())?;
    let vals: Vec<f64> = out.iter().flat_map(|e| e.metrics).collect();
    d.set_item(
        "metrics",
        PyArray1::from_vec(py, vals).reshape([s, SENS_METRICS.len()])?,
    )?;
    let nm = SENS_METRICS.len();
    let mut jac = vec![0.0; s * nm * np];
    for (i, e) in out.iter().enumerate() {
        for (j, col) in e.metrics_jac.iter().enumerate() {
            for m in 0..nm {
                jac[(i * nm + m) * np + j] = col[m];
            }
        }
    }
    d.set_item(
        "metrics_jac",
        PyArray1::from_vec(py, jac).reshape([s, nm, np])?,
    )?;
    d.set_item(
        "collided",
        PyArray1::from_vec(py, out.iter().map(|e| e.collided).collect()),
    )?;
    if trajectories {
        let n = out.iter().map(|e| e.poses.len()).max().unwrap_or(0);
        type Get =
            fn(&crate::analysis::sensitivity::EpisodeSensitivity) -> (&[Pose], &[Vec<[f64; 3]>]);
        let tracks: [(&str, Get); 2] = [
            ("poses", |e| (&e.poses, &e.poses_jac)),
            ("estimates", |e| (&e.estimates, &e.estimates_jac)),
        ];
        for (name, get) in tracks {
            let mut vals = vec![f64::NAN; s * n * 3];
            let mut pj = vec![f64::NAN; s * n * 3 * np];
            for (i, e) in out.iter().enumerate() {
                let (poses, jacs) = get(e);
                for (k, (pose, jk)) in poses.iter().zip(jacs).enumerate() {
                    let b = (i * n + k) * 3;
                    vals[b..b + 3].copy_from_slice(&[pose.x, pose.y, pose.theta]);
                    for (j, dj) in jk.iter().enumerate() {
                        for c in 0..3 {
                            pj[(b + c) * np + j] = dj[c];
                        }
                    }
                }
            }
            d.set_item(name, PyArray1::from_vec(py, vals).reshape([s, n, 3])?)?;
            d.set_item(
                format!("{name}_jac"),
                PyArray1::from_vec(py, pj).reshape([s, n, 3, np])?,
            )?;
        }
        d.set_item(
            "ticks",
            PyArray1::from_vec(py, out.iter().map(|e| e.poses.len() as u64).collect()),
        )?;
    }
    Ok(d)
}

/// An experiment from the (T, 7) array `ur_cmd, ul_cmd, ur_hat, ul_hat, meas_x, meas_y,
/// meas_theta`.
fn experiment(name: &str, a: &PyReadonlyArray2<'_, f64>) -> PyResult<Experiment> {
    let shape = a.shape();
    if shape.len() != 2 || shape[1] != 7 {
        return Err(PyValueError::new_err(format!(
            "{name}: expected shape (T, 7), got {shape:?}"
        )));
    }
    let v = a.as_array();
    let rows = 0..shape[0];
    Ok(Experiment {
        cmd: rows
            .clone()
            .map(|k| Wheels::new(v[(k, 0)], v[(k, 1)]))
            .collect(),
        enc: rows
            .clone()
            .map(|k| Wheels::new(v[(k, 2)], v[(k, 3)]))
            .collect(),
        meas: rows
            .map(|k| Pose::new(v[(k, 4)], v[(k, 5)], v[(k, 6)]))
            .collect(),
    })
}

fn id_params(names: Option<Vec<String>>) -> PyResult<Vec<IdParam>> {
    match names {
        None => Ok(IdParam::DEFAULT.to_vec()),
        Some(n) => n
            .iter()
            .map(|s| IdParam::parse(s))
            .collect::<Result<_, _>>()
            .map_err(config_err),
    }
}

fn matrix(m: &nalgebra::DMatrix<f64>) -> Vec<Vec<f64>> {
    (0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect())
        .collect()
}

/// Maximum-likelihood identification of the true robot from experiment arrays (see
/// `diffsim_env.identify`).
#[pyfunction]
#[pyo3(signature = (problem, logs, params=None, validate=None, max_delay=DEFAULT_MAX_DELAY, experiments=None, check_replicates=CheckOptions::default().replicates))]
#[allow(clippy::too_many_arguments)]
pub fn identify<'py>(
    py: Python<'py>,
    problem: &PyProblem,
    logs: Vec<PyReadonlyArray2<'py, f64>>,
    params: Option<Vec<String>>,
    validate: Option<Vec<PyReadonlyArray2<'py, f64>>>,
    max_delay: usize,
    experiments: Option<Vec<PyRef<'py, PyProblem>>>,
    check_replicates: usize,
) -> PyResult<Bound<'py, PyDict>> {
    let params = id_params(params)?;
    let exps: Vec<Experiment> = logs
        .iter()
        .enumerate()
        .map(|(i, a)| experiment(&format!("logs[{i}]"), a))
        .collect::<PyResult<_>>()?;
    let vals: Vec<Experiment> = validate
        .unwrap_or_default()
        .iter()
        .enumerate()
        .map(|(i, a)| experiment(&format!("validate[{i}]"), a))
        .collect::<PyResult<_>>()?;
    let p = problem.inner.clone();
    check_experiment_problem(&p, "problem").map_err(config_err)?;
    let sensors = Sensors::of(&p);
    let c = p.config();
    // Parameters not fitted are held at the problem's robot section (the user's belief);
    // fitted ones start from the data or generic values, never from it.
    let opts = FitOptions {
        params: params.clone(),
        nominal: [
            c.estimator.wheel_radius,
            c.estimator.base_diameter,
            c.robot.time_constant,
            c.robot.slip_r,
            c.robot.slip_l,
        ],
        max_iterations: 100,
        max_delay,
    };
    // On a thread of its own, answering Ctrl-C between likelihood evaluations.
    let cancel = AtomicBool::new(false);
    let runs: Vec<Arc<Problem>> = match experiments {
        None => vec![p.clone(); exps.len()],
        Some(list) => {
            if list.len() != exps.len() {
                return Err(PyValueError::new_err(format!(
                    "experiments: {} problems for {} logs (one per log: the problem each ran)",
                    list.len(),
                    exps.len()
                )));
            }
            list.iter().map(|q| q.inner.clone()).collect()
        }
    };
    for (i, q) in runs.iter().enumerate() {
        check_experiment_problem(q, &format!("experiments[{i}]")).map_err(config_err)?;
    }
    let check_opts = CheckOptions {
        replicates: check_replicates,
        ..CheckOptions::default()
    };
    let (f, val, mc) = interruptible(py, &cancel, || -> Result<_, crate::error::ConfigError> {
        let f = fit_cancellable(&exps, &sensors, &opts, &cancel)?;
        let val = if vals.is_empty() {
            None
        } else {
            for (i, v) in vals.iter().enumerate() {
                v.check(&format!("validate[{i}]"))?;
            }
            // The fitted sensors carry the model's delay (fitted or known).
            let e = evaluate_cancellable(&vals, &f.sensors, &f.model, None, &cancel);
            Some(e.nll / e.count.max(1) as f64)
        };
        let mc = model_check(&f, &runs, &exps, &vals, &sensors, &check_opts, &cancel)?;
        Ok((f, val, mc))
    })?
    .map_err(config_err)?;
    // `params` are the continuous ones (`values`, `std`, `fim` follow them); the delay is
    // reported on its own.
    let d = named_result(py, f.params.iter().map(|p| p.name()))?;
    d.set_item("delay_ticks", f.delay_ticks)?;
    d.set_item("delay_fitted", params.contains(&IdParam::DelayTicks))?;
    d.set_item("delay_profile", f.delay_profile.clone())?;
    // The model's motor: its damping ratio (fitted or the problem's), None for first order.
    d.set_item("motor_damping", f.sensors.motor_damping)?;
    d.set_item("values", f.values.clone())?;
    d.set_item("std", f.std.clone())?;
    d.set_item("robust_std", f.robust_std.clone())?;
    d.set_item("fim", f.fim.clone())?;
    d.set_item("covariance", f.covariance.clone())?;
    d.set_item("model", f.model.to_vec())?;
    let n = &f.sensors;
    d.set_item("noise", vec![n.enc_angle_noise, n.noise_pos, n.noise_angle])?;
    d.set_item("loss", f.loss)?;
    d.set_item("validation_loss", val)?;
    d.set_item("iterations", f.iterations)?;
    d.set_item("converged", f.converged)?;
    d.set_item("warnings", f.warnings.clone())?;
    d.set_item("residual_rms", f.residual_rms)?;
    d.set_item(
        "at_bound",
        f.at_bound.iter().map(|p| p.name()).collect::<Vec<_>>(),
    )?;
    let tl = PyList::empty(py);
    for t in &f.traces {
        let td = PyDict::new(py);
        let n = t.predicted.len();
        let pred: Vec<f64> = t
            .predicted
            .iter()
            .flat_map(|p| [p.x, p.y, p.theta])
            .collect();
        td.set_item("predicted", PyArray1::from_vec(py, pred).reshape([n, 3])?)?;
        let inn: Vec<f64> = t.innovation.iter().flatten().copied().collect();
        td.set_item("innovation", PyArray1::from_vec(py, inn).reshape([n, 3])?)?;
        let is: Vec<f64> = t.innovation_std.iter().flatten().copied().collect();
        td.set_item(
            "innovation_std",
            PyArray1::from_vec(py, is).reshape([n, 3])?,
        )?;
        let m: Vec<f64> = t.motor.iter().flat_map(|w| [w.r, w.l]).collect();
        td.set_item(
            "motor",
            PyArray1::from_vec(py, m).reshape([t.motor.len(), 2])?,
        )?;
        tl.append(td)?;
    }
    d.set_item("traces", tl)?;
    d.set_item("model_check", check_dict(py, &mc)?)?;
    Ok(d)
}

/// A model check as the summary's `model_check`.
fn check_dict<'py>(py: Python<'py>, mc: &ModelCheck) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let tests = PyDict::new(py);
    for t in &mc.tests {
        let td = PyDict::new(py);
        td.set_item("what", t.what)?;
        td.set_item("statistic", t.statistic)?;
        if let Some(lo) = t.lower {
            td.set_item("lower", lo)?;
        }
        td.set_item("threshold", t.threshold)?;
        td.set_item("pass", t.pass)?;
        if let Some(dof) = t.dof {
            td.set_item("dof", dof)?;
        }
        if !t.pass {
            td.set_item("suggestion", t.suggestion.clone())?;
        }
        tests.set_item(t.name, td)?;
    }
    d.set_item("model_fits", mc.model_fits)?;
    d.set_item("tests", tests)?;
    d.set_item("failures", mc.failures())?;
    d.set_item("warning", mc.warning())?;
    d.set_item("level", mc.level)?;
    d.set_item("replicates", mc.replicates)?;
    d.set_item("lags", mc.lags)?;
    d.set_item("command_lags", mc.command_lags)?;
    d.set_item("kstep", mc.kstep)?;
    d.set_item("note", mc.note.clone())?;
    let c = &mc.correlations;
    let cd = PyDict::new(py);
    cd.set_item("encoder_acf", c.encoder_acf.clone())?;
    cd.set_item("encoder_band", c.encoder_band.clone())?;
    cd.set_item("pose_acf", c.pose_acf.clone())?;
    cd.set_item("pose_band", c.pose_band.clone())?;
    cd.set_item("command_xcorr", c.command_xcorr.clone())?;
    cd.set_item("command_band", c.command_band.clone())?;
    d.set_item("correlations", cd)?;
    Ok(d)
}

/// The information each candidate experiment carries about `params`: candidates are the
/// tracks of `seeds` drawn by `problem`'s `randomize:` section, or the `problems` listed;
/// `prior` (the information of the experiments so far) and `cost_gradient` (criterion C)
/// make the design sequential (see `crate::analysis::design`).
#[pyfunction]
#[pyo3(signature = (problem, params=None, seeds=None, problems=None, criterion="D", realizations=4, prior=None, cost_gradient=None))]
#[allow(clippy::too_many_arguments)]
pub fn design_rank<'py>(
    py: Python<'py>,
    problem: &PyProblem,
    params: Option<Vec<String>>,
    seeds: Option<PyReadonlyArray1<'py, u64>>,
    problems: Option<Vec<PyRef<'py, PyProblem>>>,
    criterion: &str,
    realizations: usize,
    prior: Option<Vec<Vec<f64>>>,
    cost_gradient: Option<Vec<f64>>,
) -> PyResult<Bound<'py, PyDict>> {
    let params = id_params(params)?;
    let prior = Prior {
        fim: match prior {
            Some(rows) => {
                let n = rows.len();
                if rows.iter().any(|r| r.len() != n) {
                    return Err(PyValueError::new_err(
                        "prior: expected a square information matrix (a list of equal rows)",
                    ));
                }
                Some(nalgebra::DMatrix::from_fn(n, n, |i, j| rows[i][j]))
            }
            None => None,
        },
        gradient: cost_gradient,
    };
    check_params(&params).map_err(config_err)?;
    let criterion = Criterion::parse(criterion).map_err(config_err)?;
    if !(1..=64).contains(&realizations) {
        return Err(PyValueError::new_err(format!(
            "realizations: must be in [1, 64], got {realizations}"
        )));
    }
    let n = seeds
        .as_ref()
        .map(|s| s.len())
        .or(problems.as_ref().map(|p| p.len()));
    if let Some(n) = n.filter(|&n| n > 10_000) {
        return Err(PyValueError::new_err(format!(
            "candidates: at most 10000, got {n}"
        )));
    }
    let base = problem.inner.clone();
    let candidates: Vec<Arc<Problem>> = match (&seeds, &problems) {
        (Some(s), None) => seeds_vec(s)?
            .iter()
            .map(|&s| track_candidate(&base, s))
            .collect::<Result<_, _>>()
            .map_err(config_err)?,
        (None, Some(list)) if !list.is_empty() => list.iter().map(|p| p.inner.clone()).collect(),
        _ => {
            return Err(PyValueError::new_err(
                "candidates: give either seeds (tracks drawn by the problem's randomize: section) or a non-empty list of problems",
            ))
        }
    };
    let noise: Vec<u64> = (0..realizations as u64).map(|i| 7_000_000 + i).collect();
    let cancel = AtomicBool::new(false);
    let ranked = interruptible(py, &cancel, || {
        rank_cancellable(&candidates, &params, &noise, criterion, &prior, &cancel)
    })?
    .map_err(config_err)?;
    let d = named_result(py, params.iter().map(|p| p.name()))?;
    d.set_item("scores", ranked.iter().map(|c| c.score).collect::<Vec<_>>())?;
    d.set_item(
        "rel_std",
        ranked.iter().map(|c| c.rel_std.clone()).collect::<Vec<_>>(),
    )?;
    d.set_item(
        "fim",
        ranked.iter().map(|c| matrix(&c.fim)).collect::<Vec<_>>(),
    )?;
    d.set_item(
        "warnings",
        ranked
            .iter()
            .map(|c| c.warnings.clone())
            .collect::<Vec<_>>(),
    )?;
    d.set_item(
        "variance_before",
        ranked.iter().map(|c| c.variance_before).collect::<Vec<_>>(),
    )?;
    d.set_item(
        "variance_after",
        ranked.iter().map(|c| c.variance_after).collect::<Vec<_>>(),
    )?;
    d.set_item(
        "model",
        candidates
            .iter()
            .map(|c| robot_model(c).to_vec())
            .collect::<Vec<_>>(),
    )?;
    let yaml = PyList::empty(py);
    for c in &candidates {
        yaml.append(PyProblem::new((**c).clone()).into_pyobject(py)?)?;
    }
    d.set_item("candidates", yaml)?;
    Ok(d)
}

//! Experiment design: rank candidate experiments by the information they carry about chosen
//! parameters of the true robot.
//!
//! For each candidate (a track drawn by the problem's `randomize:` section, or a listed
//! problem), the experiment is simulated with the problem's robot as the current belief
//! about the truth (after `diffsim identify`, the identified robot), over a few noise
//! realizations, and the Fisher information of [`crate::identify`] (slip and sensor noise
//! included) is averaged over them. Criteria, on the information in relative units
//! (`F_ij theta_i theta_j`, so that parameters of different sizes weigh alike): D-optimality
//! `ln det F`, A-optimality `-tr F^-1`, E-optimality `lambda_min(F)`; larger is better.

use std::sync::Arc;

use nalgebra::{DMatrix, SymmetricEigen};
use rayon::prelude::*;

use crate::config::ConfigError;
use crate::identify::{
    check_experiment_problem, check_params, covariance, evaluate, reduce, robot_model, selection,
    Experiment, IdParam, Sensors,
};
use crate::problem::Problem;

/// An optimality criterion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Criterion {
    D,
    A,
    E,
}

impl Criterion {
    pub fn parse(s: &str) -> Result<Self, ConfigError> {
        match s.to_ascii_uppercase().as_str() {
            "D" => Ok(Self::D),
            "A" => Ok(Self::A),
            "E" => Ok(Self::E),
            _ => Err(ConfigError::new(
                "criterion",
                format!("expected D, A or E, got {s:?}"),
            )),
        }
    }
}

/// One candidate's information.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// Fisher information of the parameters (averaged over the noise realizations).
    pub fim: DMatrix<f64>,
    /// Cramer-Rao standard deviation of each parameter relative to its value (infinite where
    /// the experiment carries no information).
    pub rel_std: Vec<f64>,
    pub score: f64,
    /// Parameters the experiment does not pin down.
    pub warnings: Vec<String>,
}

/// The criterion's value of an information matrix in relative units.
pub fn score(fs: &DMatrix<f64>, criterion: Criterion) -> f64 {
    let eig = SymmetricEigen::new(fs.clone());
    let ev: Vec<f64> = eig.eigenvalues.iter().map(|&v| v.max(0.0)).collect();
    match criterion {
        Criterion::D => ev.iter().map(|v| v.max(1e-300).ln()).sum(),
        Criterion::A => -ev.iter().map(|v| 1.0 / v.max(1e-300)).sum::<f64>(),
        Criterion::E => ev.iter().copied().fold(f64::INFINITY, f64::min),
    }
}

/// The information one experiment of `problem` carries about `params`.
pub fn candidate(
    problem: &Arc<Problem>,
    params: &[IdParam],
    noise_seeds: &[u64],
    criterion: Criterion,
) -> Result<Candidate, ConfigError> {
    if noise_seeds.is_empty() {
        return Err(ConfigError::new("realizations", "must be >= 1"));
    }
    check_params(params)?;
    check_experiment_problem(problem, "candidate")?;
    let sensors = Sensors::of(problem);
    let model = robot_model(problem);
    let a = selection(params);
    let mut fim = DMatrix::zeros(params.len(), params.len());
    for &s in noise_seeds {
        let (log, _) = crate::sim::simulate(problem.clone(), s)
            .map_err(|e| ConfigError::new("candidate", e.to_string()))?;
        let ev = evaluate(&[Experiment::from_log(&log)], &sensors, &model, None);
        fim += reduce(&ev, &a).1;
    }
    fim /= noise_seeds.len() as f64;
    let theta: Vec<f64> = params.iter().map(|p| model[p.columns()[0]]).collect();
    let th = nalgebra::DVector::from_vec(theta.clone());
    let fs = DMatrix::from_fn(fim.nrows(), fim.ncols(), |i, j| {
        fim[(i, j)] * theta[i].abs().max(1e-9) * theta[j].abs().max(1e-9)
    });
    let (cov, warnings) = covariance(&fim, &th, params);
    let rel_std = (0..params.len())
        .map(|i| cov[(i, i)].max(0.0).sqrt() / theta[i].abs().max(1e-9))
        .collect();
    Ok(Candidate {
        score: score(&fs, criterion),
        fim,
        rel_std,
        warnings,
    })
}

/// The candidate experiment of draw `seed` of `problem`'s `randomize:` section: its track
/// (start, waypoints, goal, planner time), with the problem's own robot and estimator.
pub fn track_candidate(problem: &Arc<Problem>, seed: u64) -> Result<Arc<Problem>, ConfigError> {
    if !problem.is_randomized() {
        return Err(ConfigError::new(
            "problem",
            "has no randomize: section to draw candidate tracks from",
        ));
    }
    let ep = problem.episode(seed);
    let mut cfg = ep.config().clone();
    let base = problem.config();
    cfg.robot = base.robot.clone();
    cfg.estimator.wheel_radius = base.estimator.wheel_radius;
    cfg.estimator.base_diameter = base.estimator.base_diameter;
    cfg.estimator.kind = base.estimator.kind;
    cfg.estimator.noise_pos = base.estimator.noise_pos;
    cfg.estimator.noise_angle = base.estimator.noise_angle;
    cfg.estimator.enc_angle_noise = base.estimator.enc_angle_noise;
    cfg.randomize = None;
    Ok(Arc::new(Problem::with_reference(
        cfg,
        ep.reference().clone(),
    )?))
}

/// Every candidate's information, in parallel.
pub fn rank(
    candidates: &[Arc<Problem>],
    params: &[IdParam],
    noise_seeds: &[u64],
    criterion: Criterion,
) -> Result<Vec<Candidate>, ConfigError> {
    candidates
        .par_iter()
        .enumerate()
        .map(|(i, c)| {
            candidate(c, params, noise_seeds, criterion)
                .map_err(|e| ConfigError::new(format!("candidates[{i}]: {}", e.field), e.message))
        })
        .collect()
}

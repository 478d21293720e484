//! Experiment design: rank candidate experiments by the information they carry about chosen
//! parameters of the true robot.
//!
//! For each candidate (a track drawn by the problem's `randomize:` section, or a listed
//! problem), the experiment is simulated with the problem's robot as the current belief
//! about the truth (after `diffsim identify`, the identified robot), over a few noise
//! realizations, and the Fisher information of [`crate::analysis::identify`] (slip and sensor noise
//! included) is averaged over them. Criteria, on the information in relative units
//! (`F_ij theta_i theta_j`, so that parameters of different sizes weigh alike): D-optimality
//! `ln det F`, A-optimality `-tr F^-1`, E-optimality `lambda_min(F)`; larger is better.
//!
//! **Sequential design.** With a [`Prior`] (the information of the experiments already run),
//! a candidate is scored by what the posterior would be after it: `F = F_prior + F_c`. The
//! criterion `C` (c-optimality) scores the predicted variance of a scalar that depends on
//! the parameters, `g^T F^-1 g` with `g` its gradient (in the active-learning loop, the
//! tuned controller's cost: the experiment chosen is the one expected to shrink the
//! uncertainty of the cost that matters, not of every parameter alike); the score is
//! `-ln(g^T F^+ g)` in relative units, larger is better.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use nalgebra::{DMatrix, SymmetricEigen};
use rayon::prelude::*;

use crate::analysis::identify::{
    check_experiment_problem, check_params, coords, covariance, evaluate, reduce, robot_model,
    selection, Experiment, IdParam, Sensors,
};
use crate::error::ConfigError;
use crate::problem::Problem;

/// An optimality criterion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Criterion {
    D,
    A,
    E,
    /// c-optimality for the [`Prior`]'s `gradient`.
    C,
}

impl Criterion {
    pub fn parse(s: &str) -> Result<Self, ConfigError> {
        match s.to_ascii_uppercase().as_str() {
            "D" => Ok(Self::D),
            "A" => Ok(Self::A),
            "E" => Ok(Self::E),
            "C" => Ok(Self::C),
            _ => Err(ConfigError::new(
                "criterion",
                format!("expected D, A, E or C, got {s:?}"),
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
    /// With a [`Prior`] gradient `g`: the predicted variance `g^T F^-1 g` of the quantity before
    /// the candidate (`F = F_prior`) and after it (`F_prior + F_c`), in its own units.
    pub variance_before: Option<f64>,
    pub variance_after: Option<f64>,
}

/// What is known before a candidate runs: the information of the experiments so far, and
/// for [`Criterion::C`] the gradient of the quantity whose variance is to shrink (both in the
/// absolute units of the parameters).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Prior {
    pub fim: Option<DMatrix<f64>>,
    pub gradient: Option<Vec<f64>>,
}

/// `c^T F^+ c` through the eigen-decomposition (a direction without information that `c`
/// leans on counts as unbounded: `1e300`; round-off projections, below `1e-9 |c|`, do not).
pub fn predicted_variance(fs: &DMatrix<f64>, c: &[f64]) -> f64 {
    let eig = SymmetricEigen::new(fs.clone());
    let max_ev = eig.eigenvalues.iter().fold(0.0f64, |a, &b| a.max(b));
    let norm = c.iter().map(|v| v * v).sum::<f64>().sqrt();
    let mut v = 0.0;
    for (k, &ev) in eig.eigenvalues.iter().enumerate() {
        let proj: f64 = eig
            .eigenvectors
            .column(k)
            .iter()
            .zip(c)
            .map(|(a, b)| a * b)
            .sum();
        if proj.abs() <= 1e-9 * norm {
            continue;
        }
        if ev <= max_ev * 1e-12 || ev <= 0.0 {
            return 1e300;
        }
        v += proj * proj / ev;
    }
    v
}

/// The criterion's value of an information matrix in relative units (`c`: the relative
/// gradient, for [`Criterion::C`]).
pub fn score(fs: &DMatrix<f64>, criterion: Criterion, c: Option<&[f64]>) -> f64 {
    let eig = SymmetricEigen::new(fs.clone());
    let ev: Vec<f64> = eig.eigenvalues.iter().map(|&v| v.max(0.0)).collect();
    match criterion {
        Criterion::D => ev.iter().map(|v| v.max(1e-300).ln()).sum(),
        Criterion::A => -ev.iter().map(|v| 1.0 / v.max(1e-300)).sum::<f64>(),
        Criterion::E => ev.iter().copied().fold(f64::INFINITY, f64::min),
        Criterion::C => -predicted_variance(fs, c.unwrap_or(&[])).max(1e-300).ln(),
    }
}

/// The information one experiment of `problem` carries about `params`.
pub fn candidate(
    problem: &Arc<Problem>,
    params: &[IdParam],
    noise_seeds: &[u64],
    criterion: Criterion,
    prior: &Prior,
) -> Result<Candidate, ConfigError> {
    if noise_seeds.is_empty() {
        return Err(ConfigError::new("realizations", "must be >= 1"));
    }
    check_params(params)?;
    if params.iter().any(|p| p.is_integer()) {
        return Err(ConfigError::new(
            "params",
            "robot.delay_ticks is a whole number without Fisher information: experiment design ranks by the continuous parameters (the candidates are simulated with the problem's own delay)",
        ));
    }
    if params.contains(&IdParam::MotorDamping) && problem.config().robot.motor_damping.is_none() {
        return Err(ConfigError::new(
            "params",
            "robot.motor_damping: the problem's motor is first order (no robot.motor_damping): the candidates would carry no information on a damping ratio; give the problem one (the belief about the robot)",
        ));
    }
    check_prior(prior, params.len(), criterion)?;
    check_experiment_problem(problem, "candidate")?;
    // The belief about the truth: its robot and its sensors' noise (a `sensors:` section's, with
    // which the candidate's logs are drawn).
    let sensors = Sensors::true_of(problem);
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
    let full = coords(&model, &sensors);
    let theta: Vec<f64> = params.iter().map(|p| full[p.columns()[0]]).collect();
    let th = nalgebra::DVector::from_vec(theta.clone());
    let post = match &prior.fim {
        Some(f) => f + &fim,
        None => fim.clone(),
    };
    let sc = |i: usize| theta[i].abs().max(1e-9);
    let fs = DMatrix::from_fn(post.nrows(), post.ncols(), |i, j| {
        post[(i, j)] * sc(i) * sc(j)
    });
    let c_rel: Option<Vec<f64>> = prior
        .gradient
        .as_ref()
        .map(|g| g.iter().enumerate().map(|(i, v)| v * sc(i)).collect());
    let (cov, warnings) = covariance(&post, &th, params);
    let scaled =
        |f: &DMatrix<f64>| DMatrix::from_fn(f.nrows(), f.ncols(), |i, j| f[(i, j)] * sc(i) * sc(j));
    let variance_after = c_rel.as_deref().map(|c| predicted_variance(&fs, c));
    let variance_before = c_rel.as_deref().map(|c| match &prior.fim {
        Some(f) => predicted_variance(&scaled(f), c),
        None => 1e300,
    });
    let rel_std = (0..params.len())
        .map(|i| cov[(i, i)].max(0.0).sqrt() / theta[i].abs().max(1e-9))
        .collect();
    Ok(Candidate {
        score: score(&fs, criterion, c_rel.as_deref()),
        fim,
        rel_std,
        warnings,
        variance_before,
        variance_after,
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
    let ep = problem
        .try_episode(seed)
        .map_err(|e| ConfigError::new(format!("candidate track {seed}"), e.to_string()))?;
    let mut cfg = ep.config().clone();
    let base = problem.config();
    cfg.robot = base.robot.clone();
    cfg.estimator.wheel_radius = base.estimator.wheel_radius;
    cfg.estimator.base_diameter = base.estimator.base_diameter;
    cfg.estimator.kind = base.estimator.kind;
    cfg.estimator.noise_pos = base.estimator.noise_pos;
    cfg.estimator.noise_angle = base.estimator.noise_angle;
    cfg.estimator.enc_angle_noise = base.estimator.enc_angle_noise;
    cfg.sensors = base.sensors;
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
    prior: &Prior,
) -> Result<Vec<Candidate>, ConfigError> {
    rank_cancellable(
        candidates,
        params,
        noise_seeds,
        criterion,
        prior,
        &AtomicBool::new(false),
    )
}

/// [`rank`], answering `cancel` between candidates: once it is set, no candidate starts and
/// the ranking stops with [`crate::analysis::identify::interrupted`].
pub fn rank_cancellable(
    candidates: &[Arc<Problem>],
    params: &[IdParam],
    noise_seeds: &[u64],
    criterion: Criterion,
    prior: &Prior,
    cancel: &AtomicBool,
) -> Result<Vec<Candidate>, ConfigError> {
    check_prior(prior, params.len(), criterion)?;
    candidates
        .par_iter()
        .enumerate()
        .map(|(i, c)| {
            if cancel.load(Ordering::Relaxed) {
                return Err(crate::analysis::identify::interrupted());
            }
            candidate(c, params, noise_seeds, criterion, prior)
                .map_err(|e| ConfigError::new(format!("candidates[{i}]: {}", e.field), e.message))
        })
        .collect()
}

/// A prior of the right size, finite, and a gradient where the criterion needs one.
fn check_prior(prior: &Prior, n: usize, criterion: Criterion) -> Result<(), ConfigError> {
    if let Some(f) = &prior.fim {
        if f.nrows() != n || f.ncols() != n {
            return Err(ConfigError::new(
                "prior",
                format!(
                    "expected a {n} x {n} information matrix (one row per parameter), got {} x {}",
                    f.nrows(),
                    f.ncols()
                ),
            ));
        }
        if !f.iter().all(|v| v.is_finite()) {
            return Err(ConfigError::new("prior", "must be finite"));
        }
    }
    match &prior.gradient {
        Some(g) if g.len() != n => Err(ConfigError::new(
            "cost_gradient",
            format!("expected {n} entries (one per parameter), got {}", g.len()),
        )),
        Some(g) if !g.iter().all(|v| v.is_finite()) => {
            Err(ConfigError::new("cost_gradient", "must be finite"))
        }
        None if criterion == Criterion::C => Err(ConfigError::new(
            "cost_gradient",
            "criterion C needs the gradient of the cost with respect to the parameters",
        )),
        _ => Ok(()),
    }
}

//! The model check of an identification: do the logs look like the fitted model's own?
//!
//! A fit always converges to something; the check asks whether the data are what the fitted
//! model would produce. It runs the standard residual tests of system identification on the
//! errors the fit's own likelihood uses (the encoder residuals `(u_hat_k - w_{k-1}) /
//! sigma_e` and the pose innovations of the filter, each normalized):
//!
//! - **whiteness** (Ljung-Box): `Q = n (n + 2) sum_{j=1..L} rho_j^2 / (n - j)` per signal,
//!   summed over the signals (the two encoders; the three pose components), with the
//!   autocorrelation `rho_j` taken about zero (the model's errors have mean zero: a bias is
//!   a misfit too) and pooled over the logs. Its chi-square degrees of freedom, `signals * L`
//!   less the fitted parameters, are reported; the threshold is calibrated (below);
//! - **the command** (cross-correlation): `S = n sum_{j=1..M} r_j^2` per wheel, `r_j` the
//!   correlation of the encoder residual of tick `k + j` with the command increment
//!   `c_k - c_{k-1}` of tick `k` (the commands are smooth; their increments are the
//!   prewhitened input). With feedback the residual of tick `k` moves later commands, but no
//!   residual of a right model follows an earlier command: an actuation delay or an
//!   unmodelled motor shows here, at the lags it lasts;
//! - **size**: the mean normalized innovation squared (NIS, `y^T S^-1 y`, 3 on average) and
//!   the mean squared encoder residual (1), each within a two-sided band;
//! - **the noise model**: the largest ratio of the robust (sandwich) to the Fisher standard
//!   deviation of the fitted parameters;
//! - **held-out logs** (when given): the mean squared k-step prediction error of the pose
//!   (normalized by the sensor noise) on them against the logs fitted;
//! - **the data sheet** (when the noise is fitted): each identified noise level against the
//!   estimator's stated one, within a factor ([`CheckOptions::noise_factor`]; a tolerance of
//!   the data sheet, not calibrated).
//!
//! **Calibration.** Feedback, the filter's linearization and the uniform slip move these
//! statistics from their textbook distributions, so the thresholds come from a parametric
//! bootstrap: [`CheckOptions::replicates`] closed-loop simulations of the identified model
//! itself (the experiment's problem with the fitted robot and noise, the logs' length and
//! missing poses), each scored exactly as the logs are. A scaled chi-square `a chi2(nu)`
//! matched to the replicates' mean and variance gives the whiteness and command thresholds, a
//! normal the size bands, a log-normal the ratios. Each of the `m` calibrated tests is at
//! level `level / m` (Bonferroni), so a model of the logs' own structure fails at most
//! `level` of the time (measured: `scripts/bench_check.py`).

// Lag and signal loops index several arrays at once, as the formulas do.
#![allow(clippy::needless_range_loop)]

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use crate::analysis::identify::{
    covariance, evaluate_cancellable, interrupted, reduce, robust_std, selection, Experiment, Fit,
    Sensors, Trace, MIN_ENC_SPEED_STD,
};
use crate::error::ConfigError;
use crate::math::{wrap_angle, Pose};
use crate::model::robot::kinematics;
use crate::problem::Problem;
use crate::sim::Sim;

/// Settings of the check.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckOptions {
    /// Lags of the whiteness tests (`L`).
    pub lags: usize,
    /// Lags of the command test (`M`, ticks 1..M).
    pub command_lags: usize,
    /// Closed-loop simulations of the fitted model the thresholds are calibrated on (0: the
    /// textbook distributions instead).
    pub replicates: usize,
    /// The false-alarm rate of the whole check (split over its calibrated tests).
    pub level: f64,
    /// The horizon of the held-out k-step prediction, in ticks.
    pub kstep: usize,
    /// The identified noise may differ from the data sheet by at most this factor.
    pub noise_factor: f64,
    /// The first seed of the bootstrap's simulations.
    pub seed: u64,
}

impl Default for CheckOptions {
    fn default() -> Self {
        Self {
            lags: 10,
            command_lags: 10,
            replicates: 200,
            level: 0.02,
            kstep: 20,
            noise_factor: 10.0,
            seed: 0x00c4_ec4b,
        }
    }
}

/// One test's verdict.
#[derive(Debug, Clone, PartialEq)]
pub struct TestOutcome {
    pub name: &'static str,
    /// What it measures, in a phrase.
    pub what: &'static str,
    pub statistic: f64,
    /// The band the statistic must lie in (`lower` only for two-sided tests).
    pub lower: Option<f64>,
    pub threshold: f64,
    pub pass: bool,
    /// The chi-square degrees of freedom of the textbook test (whiteness, command).
    pub dof: Option<usize>,
    /// What a failure suggests (empty when it passes).
    pub suggestion: String,
}

/// Correlations for plots, with the calibrated per-lag band (the bootstrap's 99 % spread).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Correlations {
    /// Encoder residual autocorrelation at lags 0..=L (mean over the wheels).
    pub encoder_acf: Vec<f64>,
    /// Pose innovation autocorrelation at lags 0..=L (mean over x, y, heading).
    pub pose_acf: Vec<f64>,
    /// Cross-correlation of the encoder residual with the command increment at lags 1..=M
    /// (mean over the wheels).
    pub command_xcorr: Vec<f64>,
    pub encoder_band: Vec<f64>,
    pub pose_band: Vec<f64>,
    pub command_band: Vec<f64>,
}

/// The check of one fit.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelCheck {
    pub tests: Vec<TestOutcome>,
    /// Every test passes.
    pub model_fits: bool,
    pub level: f64,
    /// The simulations the thresholds come from (0: the textbook distributions).
    pub replicates: usize,
    pub lags: usize,
    pub command_lags: usize,
    pub kstep: usize,
    pub correlations: Correlations,
    /// Why the calibration fell back to the textbook distributions, if it did.
    pub note: Option<String>,
}

impl ModelCheck {
    /// The one warning line of a failed check: the failed tests, and what the first (the
    /// most specific: the tests are in that order) suggests; `None` when the model fits.
    pub fn warning(&self) -> Option<String> {
        let failed: Vec<&TestOutcome> = self.tests.iter().filter(|t| !t.pass).collect();
        let first = failed.first()?;
        Some(format!(
            "model check: the model does not fit the logs ({} of {} tests fail at a {} % false-alarm rate: {}): {}",
            failed.len(),
            self.tests.len(),
            100.0 * self.level,
            failed.iter().map(|t| t.name).collect::<Vec<_>>().join(", "),
            first.suggestion
        ))
    }

    /// The failed tests, each `name: suggestion`.
    pub fn failures(&self) -> Vec<String> {
        self.tests
            .iter()
            .filter(|t| !t.pass)
            .map(|t| format!("{} ({}): {}", t.name, t.what, t.suggestion))
            .collect()
    }
}

/// The residual statistics of a model on a set of experiments (one definition for the logs
/// and the bootstrap's replicates).
#[derive(Debug, Clone, Default)]
struct Stats {
    encoder_q: f64,
    pose_q: f64,
    command_s: f64,
    nis_mean: f64,
    encoder_ms: f64,
    /// `sum_c n mean(z_c)^2` of the position innovations in the robot's frame (along-track,
    /// lateral).
    bias: f64,
    /// `n mean(z)^2` of the heading innovations.
    heading_bias: f64,
    /// `n rho^2` of the correlation of the NIS with the wheel speed.
    speed: f64,
    /// Mean squared normalized k-step prediction error (NaN without enough ticks).
    kstep_ms: f64,
    /// Per wheel, the least-squares gain of the encoders on the model's motor output (1 for
    /// a right model: -1 for an encoder wired backwards, 57 for one in deg/s, 0.7 for a
    /// motor that gives 70 % of its command).
    encoder_gain: [f64; 2],
    /// The least-squares gain of the measured heading change on the model's between measured
    /// ticks at least [`TURN_WINDOW`] apart (-1 when left and right are swapped).
    turn_gain: f64,
    /// The longest run of consecutive pose measurements equal to the bit (1 for a sensor
    /// with noise; more for one that froze or holds its last value).
    frozen: usize,
    /// Where that run starts: the log and its tick.
    frozen_at: (usize, usize),
    encoder_acf: Vec<f64>,
    pose_acf: Vec<f64>,
    command_xcorr: Vec<f64>,
}

/// Sums of products at lags `0..=lags` of `x_{k+j} y_k` over ticks where both are finite,
/// and the count of lag 0's pairs.
fn lagged(x: &[f64], y: &[f64], lags: usize, acc: &mut [f64], cnt: &mut usize) {
    let n = x.len().min(y.len());
    for j in 0..=lags {
        for k in 0..n.saturating_sub(j) {
            let (a, b) = (x[k + j], y[k]);
            if a.is_finite() && b.is_finite() {
                acc[j] += a * b;
                if j == 0 {
                    *cnt += 1;
                }
            }
        }
    }
}

/// Ljung-Box `Q` of pooled sums (`c[0]` the lag-0 sum of squares over `n` values) and the
/// autocorrelations.
fn ljung_box(c: &[f64], n: usize) -> (f64, Vec<f64>) {
    let nf = n as f64;
    let rho: Vec<f64> = c.iter().map(|v| v / c[0].max(1e-300)).collect();
    let q = (1..c.len())
        .map(|j| rho[j] * rho[j] / (nf - j as f64).max(1.0))
        .sum::<f64>()
        * nf
        * (nf + 2.0);
    (q, rho)
}

/// Ticks per window of the turn gain: short, so that no window turns near half a revolution
/// (a robot with swapped wheels spins), and many, so that the sum sees the turn through the
/// heading noise.
const TURN_WINDOW: usize = 5;

/// The normalized encoder residuals of tick `k` (`NaN` at tick 0, read before any output).
fn encoder_residuals(exp: &Experiment, tr: &Trace, sig_e: f64) -> [Vec<f64>; 2] {
    let n = exp.enc.len();
    let mut out = [vec![f64::NAN; n], vec![f64::NAN; n]];
    for k in 1..n {
        out[0][k] = (exp.enc[k].r - tr.motor[k - 1].r) / sig_e;
        out[1][k] = (exp.enc[k].l - tr.motor[k - 1].l) / sig_e;
    }
    out
}

fn stats(
    exps: &[Experiment],
    traces: &[Trace],
    sensors: &Sensors,
    model: &crate::analysis::identify::Model,
    opts: &CheckOptions,
) -> Stats {
    let (l, m) = (opts.lags, opts.command_lags);
    let sig_e = (sensors.enc_angle_noise / sensors.dt).max(MIN_ENC_SPEED_STD);
    let mut enc = [vec![0.0; l + 1], vec![0.0; l + 1]];
    let mut n_enc = [0usize; 2];
    let mut pose = [vec![0.0; l + 1], vec![0.0; l + 1], vec![0.0; l + 1]];
    let mut n_pose = [0usize; 3];
    let mut xc = [vec![0.0; m + 1], vec![0.0; m + 1]];
    let mut uu = [0.0; 2];
    let (mut nis, mut n_nis) = (0.0, 0usize);
    let mut body = [0.0; 3];
    // Sums for the NIS-speed correlation: n, sx, sy, sxx, syy, sxy.
    let mut sp = [0.0; 6];
    let (mut kss, mut n_ks) = (0.0, 0usize);
    let (mut swe, mut sww) = ([0.0; 2], [0.0; 2]);
    let (mut szm, mut smm) = (0.0, 0.0);
    let (mut frozen, mut frozen_at) = (0usize, (0usize, 0usize));
    let std = [sensors.noise_pos, sensors.noise_pos, sensors.noise_angle];
    let r_over_l = model[0] / model[1];
    for (i_log, (exp, tr)) in exps.iter().zip(traces).enumerate() {
        let res = encoder_residuals(exp, tr, sig_e);
        for k in 1..exp.enc.len() {
            let (e, m) = (exp.enc[k], tr.motor[k - 1]);
            swe[0] += e.r * m.r;
            swe[1] += e.l * m.l;
            sww[0] += m.r * m.r;
            sww[1] += m.l * m.l;
        }
        // The heading change between measured ticks at least TURN_WINDOW apart (the next
        // measured one: a slower pose sensor has fewer) against the model's turn from its
        // motor outputs in between.
        let n = exp.meas.len();
        let mut anchor = exp.meas.iter().position(|z| z.theta.is_finite());
        for k in 0..n {
            let Some(t) = anchor else { break };
            let b = exp.meas[k];
            if k < t + TURN_WINDOW || !b.theta.is_finite() {
                continue;
            }
            let dm: f64 = tr.motor[t..k]
                .iter()
                .map(|w| (w.r - w.l) * r_over_l * sensors.dt)
                .sum();
            // The measured change unwrapped about the model's.
            let dz = dm + wrap_angle(b.theta - exp.meas[t].theta - dm);
            szm += dz * dm;
            smm += dm * dm;
            anchor = Some(k);
        }
        // Runs of pose measurements equal to the bit.
        let mut run = 1;
        for k in 1..n {
            let (a, b) = (exp.meas[k - 1], exp.meas[k]);
            if b.x.is_finite() && a.x == b.x && a.y == b.y && a.theta == b.theta {
                run += 1;
                if run > frozen {
                    frozen = run;
                    frozen_at = (i_log, k + 1 - run);
                }
            } else {
                run = 1;
            }
        }
        for w in 0..2 {
            lagged(&res[w], &res[w], l, &mut enc[w], &mut n_enc[w]);
            let du: Vec<f64> = (0..exp.cmd.len())
                .map(|k| {
                    let c = |k: usize| if w == 0 { exp.cmd[k].r } else { exp.cmd[k].l };
                    if k == 0 {
                        c(0)
                    } else {
                        c(k) - c(k - 1)
                    }
                })
                .collect();
            let mut ignored = 0;
            lagged(&res[w], &du, m, &mut xc[w], &mut ignored);
            // Sum of squares of the increments over the residual's ticks.
            uu[w] += du
                .iter()
                .zip(&res[w])
                .filter(|(_, r)| r.is_finite())
                .map(|(u, _)| u * u)
                .sum::<f64>();
        }
        for c in 0..3 {
            let z: Vec<f64> = tr
                .innovation
                .iter()
                .zip(&tr.innovation_std)
                .map(|(y, s)| y[c] / s[c])
                .collect();
            lagged(&z, &z, l, &mut pose[c], &mut n_pose[c]);
        }
        for k in 1..tr.nis.len() {
            let v = tr.nis[k];
            if !v.is_finite() {
                continue;
            }
            nis += v;
            n_nis += 1;
            let (y, sd) = (tr.innovation[k], tr.innovation_std[k]);
            let (sin, cos) = tr.predicted[k].theta.sin_cos();
            let sxy = ((sd[0] * sd[0] + sd[1] * sd[1]) * 0.5).sqrt();
            body[0] += (cos * y[0] + sin * y[1]) / sxy;
            body[1] += (-sin * y[0] + cos * y[1]) / sxy;
            body[2] += y[2] / sd[2];
            let w = tr.motor[k - 1];
            let speed = 0.5 * (w.r.abs() + w.l.abs());
            for (i, a) in [1.0, speed, v, speed * speed, v * v, speed * v]
                .iter()
                .enumerate()
            {
                sp[i] += a;
            }
        }
        // k-step predictions: from the filtered pose of tick t, the model's motor outputs of
        // ticks t..t+k-1 through the kinematics (no slip: its mean), against tick t+k's pose.
        let n = exp.meas.len();
        let k = opts.kstep.max(1);
        for t in 0..n.saturating_sub(k) {
            let z = exp.meas[t + k];
            let f = tr.filtered[t];
            if !(f.x.is_finite() && z.x.is_finite()) {
                continue;
            }
            let mut x = f;
            for i in 0..k {
                kinematics(&mut x, tr.motor[t + i], model[0], r_over_l, sensors.dt);
            }
            let e = [z.x - x.x, z.y - x.y, wrap_angle(z.theta - x.theta)];
            for c in 0..3 {
                kss += (e[c] / std[c].max(1e-12)).powi(2);
            }
            n_ks += 3;
        }
    }
    let nf = n_nis.max(1) as f64;
    let cov = sp[5] / nf - sp[1] * sp[2] / nf / nf;
    let var_s = sp[3] / nf - (sp[1] / nf).powi(2);
    let var_n = sp[4] / nf - (sp[2] / nf).powi(2);
    let rho = cov / (var_s * var_n).sqrt().max(1e-300);
    let mut out = Stats {
        encoder_gain: [0, 1].map(|w| swe[w] / sww[w].max(1e-300)),
        turn_gain: if smm > 0.0 { szm / smm } else { 1.0 },
        frozen: frozen.max(1),
        frozen_at,
        nis_mean: nis / nf,
        bias: body[..2].iter().map(|b| b * b / nf).sum(),
        heading_bias: body[2] * body[2] / nf,
        speed: if var_s > 0.0 { nf * rho * rho } else { 0.0 },
        kstep_ms: if n_ks > 0 {
            kss / n_ks as f64
        } else {
            f64::NAN
        },
        encoder_acf: vec![0.0; l + 1],
        pose_acf: vec![0.0; l + 1],
        command_xcorr: vec![0.0; m],
        ..Default::default()
    };
    let mut ss = 0.0;
    for w in 0..2 {
        let (q, rho) = ljung_box(&enc[w], n_enc[w]);
        out.encoder_q += q;
        ss += enc[w][0];
        for j in 0..=l {
            out.encoder_acf[j] += rho[j] / 2.0;
        }
        let norm = (enc[w][0] * uu[w]).sqrt().max(1e-300);
        for j in 1..=m {
            let r = xc[w][j] / norm;
            out.command_s += n_enc[w] as f64 * r * r;
            out.command_xcorr[j - 1] += r / 2.0;
        }
    }
    out.encoder_ms = ss / (n_enc[0] + n_enc[1]).max(1) as f64;
    for c in 0..3 {
        let (q, rho) = ljung_box(&pose[c], n_pose[c]);
        out.pose_q += q;
        for j in 0..=l {
            out.pose_acf[j] += rho[j] / 3.0;
        }
    }
    out
}

/// The largest robust-to-Fisher standard deviation ratio of the identifiable parameters.
fn robust_ratio(std: &[f64], robust: &[f64]) -> f64 {
    std.iter()
        .zip(robust)
        .filter(|(s, r)| s.is_finite() && r.is_finite() && **s > 0.0)
        .map(|(s, r)| r / s)
        .fold(f64::NAN, f64::max)
}

/// One bootstrap replicate's statistics (and its robust ratio).
struct Replicate {
    stats: Stats,
    ratio: f64,
}

/// The experiment's problem with the fitted robot and sensor noise: what the bootstrap
/// simulates.
fn fitted_problem(problem: &Problem, fit: &Fit) -> Result<Arc<Problem>, ConfigError> {
    let mut c = problem.config().clone();
    let [r, base, tau, sr, sl] = fit.model;
    c.robot.wheel_radius = r;
    c.robot.base_diameter = base;
    c.robot.time_constant = tau;
    c.robot.slip_r = sr;
    c.robot.slip_l = sl;
    c.robot.delay_ticks = fit.delay_ticks as u32;
    c.robot.motor_damping = fit.sensors.motor_damping;
    let s = &fit.sensors;
    c.sensors = Some(crate::config::SensorsConfig {
        noise_pos: Some(s.noise_pos),
        noise_angle: Some(s.noise_angle),
        enc_angle_noise: Some(s.enc_angle_noise),
    });
    Problem::new(c).map(Arc::new)
}

/// A closed-loop run of `problem` shaped as `like`: its length (at most the problem's) and
/// its ticks without a pose.
fn simulate_like(problem: &Arc<Problem>, seed: u64, like: &Experiment) -> Experiment {
    let mut sim = Sim::new(problem.clone(), seed);
    // A log of at most MAX_LOG_TICKS: the problem was checked when the fit's logs were.
    let _ = sim.enable_log();
    let n = like.cmd.len();
    while !sim.done() && sim.k() < n {
        let _ = sim.tick(crate::control::Command::Controller);
    }
    let mut e = Experiment::from_log(sim.log().unwrap_or(&[]));
    for (z, real) in e.meas.iter_mut().zip(&like.meas) {
        if !real.x.is_finite() {
            *z = Pose::new(f64::NAN, f64::NAN, f64::NAN);
        }
    }
    e
}

fn replicate(
    fit: &Fit,
    problems: &[Arc<Problem>],
    exps: &[Experiment],
    seed: u64,
    opts: &CheckOptions,
    cancel: &AtomicBool,
) -> Option<Replicate> {
    let sims: Vec<Experiment> = problems
        .iter()
        .zip(exps)
        .enumerate()
        .map(|(i, (p, e))| simulate_like(p, seed.wrapping_add(i as u64 * 7919), e))
        .collect();
    if sims.iter().any(|e| e.check("bootstrap").is_err()) {
        return None;
    }
    let mut traces = Vec::new();
    let ev = evaluate_cancellable(&sims, &fit.sensors, &fit.model, Some(&mut traces), cancel);
    if cancel.load(Ordering::Relaxed) || !ev.nll.is_finite() {
        return None;
    }
    let params: Vec<_> = fit
        .params
        .iter()
        .copied()
        .filter(|p| !p.is_integer())
        .collect();
    let a = selection(&params);
    let (_, f) = reduce(&ev, &a);
    let theta = nalgebra::DVector::from_vec(fit.values.clone());
    let (cov, _) = covariance(&f, &theta, &params);
    let std: Vec<f64> = (0..params.len())
        .map(|i| cov[(i, i)].max(0.0).sqrt())
        .collect();
    let j = nalgebra::DMatrix::from_fn(ev.scores.len(), ev.scores.len(), |r, c| ev.scores[r][c]);
    let robust = robust_std(&cov, &(a.transpose() * j * &a), &std);
    Some(Replicate {
        stats: stats(&sims, &traces, &fit.sensors, &fit.model, opts),
        ratio: robust_ratio(&std, &robust),
    })
}

/// Mean and standard deviation of the finite values.
fn moments(v: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let v: Vec<f64> = v.filter(|x| x.is_finite()).collect();
    if v.len() < 10 {
        return None;
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
    Some((m, var.sqrt()))
}

/// The standard normal quantile (Acklam's rational approximation, relative error < 1.2e-9).
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.383_577_518_672_69e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let p = p.clamp(1e-300, 1.0 - 1e-16);
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

/// The `p` quantile of a chi-square with `nu` degrees of freedom (Wilson-Hilferty).
pub fn chi2_quantile(p: f64, nu: f64) -> f64 {
    let z = normal_quantile(p);
    let h = 2.0 / (9.0 * nu);
    (nu * (1.0 - h + z * h.sqrt()).powi(3)).max(0.0)
}

/// The upper `1 - alpha` threshold of a chi-square-like statistic: a scaled chi-square
/// matched to the replicates' moments, or `chi2(dof)` without them.
fn chi2_threshold(samples: Option<(f64, f64)>, dof: f64, alpha: f64) -> f64 {
    match samples {
        Some((m, s)) if m > 0.0 && s > 0.0 => {
            let (a, nu) = (s * s / (2.0 * m), 2.0 * m * m / (s * s));
            a * chi2_quantile(1.0 - alpha, nu)
        }
        _ => chi2_quantile(1.0 - alpha, dof.max(1.0)),
    }
}

/// The model check of `fit` on its logs `exps` (each run by `problems[i]`) and the held-out
/// logs `vals` (run by `problems[0]`), at the fit's own traces.
pub fn check(
    fit: &Fit,
    problems: &[Arc<Problem>],
    exps: &[Experiment],
    vals: &[Experiment],
    stated: &Sensors,
    opts: &CheckOptions,
    cancel: &AtomicBool,
) -> Result<ModelCheck, ConfigError> {
    let (l, m) = (opts.lags, opts.command_lags);
    let logs = stats(exps, &fit.traces, &fit.sensors, &fit.model, opts);
    let held_out = if vals.is_empty() {
        None
    } else {
        let mut tr = Vec::new();
        evaluate_cancellable(vals, &fit.sensors, &fit.model, Some(&mut tr), cancel);
        Some(stats(vals, &tr, &fit.sensors, &fit.model, opts))
    };
    if cancel.load(Ordering::Relaxed) {
        return Err(interrupted());
    }
    // The bootstrap: the fitted model, closed loop, on both cores.
    let mut note = None;
    let fitted: Result<Vec<_>, _> = problems.iter().map(|p| fitted_problem(p, fit)).collect();
    let reps: Vec<Replicate> = match fitted {
        Err(e) => {
            note = Some(format!(
                "the fitted model cannot be simulated ({e}): textbook thresholds"
            ));
            Vec::new()
        }
        Ok(fp) => {
            let seeds: Vec<u64> = (0..opts.replicates as u64)
                .map(|b| opts.seed.wrapping_add(b * 104_729))
                .collect();
            let half = seeds.len().div_ceil(2);
            let run = |chunk: &[u64]| -> Vec<Replicate> {
                chunk
                    .iter()
                    .filter_map(|&s| replicate(fit, &fp, exps, s, opts, cancel))
                    .collect()
            };
            std::thread::scope(|sc| {
                let (a, b) = seeds.split_at(half.min(seeds.len()));
                let h = sc.spawn(|| run(b));
                let mut out = run(a);
                out.extend(h.join().unwrap_or_default());
                out
            })
        }
    };
    if cancel.load(Ordering::Relaxed) {
        return Err(interrupted());
    }
    if opts.replicates > 0 && reps.len() < opts.replicates / 2 && note.is_none() {
        note = Some(format!(
            "only {} of {} bootstrap simulations could be scored: textbook thresholds",
            reps.len(),
            opts.replicates
        ));
    }
    let calibrated = note.is_none() && !reps.is_empty();
    let sample = |f: &dyn Fn(&Replicate) -> f64| {
        if calibrated {
            moments(reps.iter().map(f))
        } else {
            None
        }
    };
    let p = fit.values.len();
    let mut calibrated_tests = 9;
    if held_out.is_some() && calibrated {
        calibrated_tests += 1;
    }
    let alpha = opts.level / calibrated_tests as f64;
    let z1 = normal_quantile(1.0 - alpha);
    let z2 = normal_quantile(1.0 - alpha / 2.0);
    let mut tests = Vec::new();
    let dt_ms = fit.sensors.dt * 1e3;

    // A driver's mistakes first: they explain everything after them.
    let (log, tick) = logs.frozen_at;
    tests.push(TestOutcome {
        name: "pose_frozen",
        what: "longest run of pose measurements equal to the bit (1 for a sensor with noise)",
        statistic: logs.frozen as f64,
        lower: None,
        threshold: 1.0,
        pass: logs.frozen <= 1,
        dof: None,
        suggestion: format!(
            "the pose measurement repeats one value for {} ticks from row {} of log {}: a pose sensor that froze (tracking lost) or holds its last value (a slower sensor: leave meas_* NaN on the ticks without a new pose)",
            logs.frozen,
            tick + 1,
            log + 1
        ),
    });
    // No motor runs at twice its top speed (a second-order one overshoots by less): encoders
    // beyond it are in other units.
    let top = fit.sensors.max_wheel_speed;
    // The data sheet's encoder noise: a fitted one may have absorbed the misfit.
    let sig_e = (stated.enc_angle_noise / stated.dt).max(MIN_ENC_SPEED_STD);
    let fastest = exps
        .iter()
        .flat_map(|e| e.enc.iter().flat_map(|w| [w.r.abs(), w.l.abs()]))
        .fold(0.0, f64::max);
    let limit = 2.0 * top + 6.0 * sig_e;
    tests.push(TestOutcome {
        name: "encoder_range",
        what: "fastest encoder reading over the top wheel speed (max_wheel_speed)",
        statistic: fastest / top,
        lower: None,
        threshold: limit / top,
        pass: fastest <= limit,
        dof: None,
        suggestion: format!(
            "the encoders read up to {:.1} times the top wheel speed {top} rad/s, which no motor reaches: encoders in other units (deg/s are 57.3 times rad/s) or a wrong counts-per-revolution",
            fastest / top
        ),
    });
    let gains = logs.encoder_gain;
    let (mu, sd) = sample(&|r| 0.5 * (r.stats.encoder_gain[0] + r.stats.encoder_gain[1]))
        .map(|(m, s)| (m, s * std::f64::consts::SQRT_2))
        .unwrap_or((1.0, 0.01));
    // At least 10 % either way: the test is for a driver's gross mistakes (a sign, a unit, a
    // weak motor); a small misfit of the motor shows in the tests after it, which say more.
    let half = (z2 * sd).max(0.1);
    let (lo, hi) = (mu - half, mu + half);
    let worst = if (gains[0] - 1.0).abs() >= (gains[1] - 1.0).abs() {
        0
    } else {
        1
    };
    let g = gains[worst];
    let wheel = ["right (ur_hat)", "left (ul_hat)"][worst];
    tests.push(TestOutcome {
        name: "encoder_gain",
        what: "encoder speed over the model's motor output, per wheel (the farther from 1; its band at least 10 % wide)",
        statistic: g,
        lower: Some(lo),
        threshold: hi,
        pass: gains.iter().all(|g| *g > 0.0 && (lo..=hi).contains(g)),
        dof: None,
        suggestion: if g < 0.0 {
            format!("the {wheel} encoder reads {g:.2} times its motor's speed: wired backwards, or its sign flipped in the driver")
        } else if g > 3.0 {
            format!("the {wheel} encoder reads {g:.1} times its motor's speed: encoders in other units (deg/s are 57.3 times rad/s) or a wrong counts-per-revolution")
        } else {
            format!("the {wheel} wheel turns {:.0} % of what its command gives in the model: a weaker motor, another gear ratio, or a command scaled in the driver", 100.0 * g)
        },
    });
    // The sign of the turn only: its size is the geometry's, which the fit and the tests
    // below see better.
    let tg = logs.turn_gain;
    tests.push(TestOutcome {
        name: "turn_direction",
        what: "measured heading change over the model's, in windows of 5 ticks (> 0)",
        statistic: tg,
        lower: Some(0.0),
        threshold: f64::INFINITY,
        pass: tg > 0.0,
        dof: None,
        suggestion: format!("the robot turns against its commands ({tg:.2} times the model's turn): left and right swapped (the motors, or the commands or encoders in the driver)"),
    });

    // The command test, and the lags its correlation lasts over.
    let dof = 2 * m;
    let thr = chi2_threshold(sample(&|r| r.stats.command_s), dof as f64, alpha);
    let band: Vec<f64> = (0..m)
        .map(|j| {
            sample(&|r| r.stats.command_xcorr[j])
                .map(|(_, s)| 2.576 * s)
                .unwrap_or(f64::NAN)
        })
        .collect();
    let lags_out: Vec<usize> = (0..m)
        .filter(|&j| {
            let b = if band[j].is_finite() {
                band[j]
            } else {
                2.576 / (exps.iter().map(|e| e.cmd.len()).sum::<usize>() as f64).sqrt()
            };
            logs.command_xcorr[j].abs() > b
        })
        .map(|j| j + 1)
        .collect();
    let span = match (lags_out.first(), lags_out.last()) {
        (Some(a), Some(b)) if a != b => format!("{a}-{b} ticks"),
        (Some(a), _) => format!("{a} tick{}", if *a == 1 { "" } else { "s" }),
        _ => "several ticks".into(),
    };
    // A delay of d ticks peaks the correlation near lag d + 1 (measured on the stand-in).
    let peak = (0..m)
        .max_by(|&a, &b| {
            logs.command_xcorr[a]
                .abs()
                .total_cmp(&logs.command_xcorr[b].abs())
        })
        .map_or(1, |j| j + 1);
    let delay_hint = if fit.delay_ticks == 0 && !fit.params.iter().any(|p| p.is_integer()) {
        format!(
            "the motor answers later than the model's lag: an actuation delay of about {:.0} ms (identify robot.delay_ticks) or a slower, second-order motor (identify robot.motor_damping)",
            (peak.saturating_sub(1).max(1)) as f64 * dt_ms
        )
    } else {
        format!(
            "a motor its lag and {}-tick delay do not describe (a second-order motor: identify robot.motor_damping; or a deadzone)",
            fit.delay_ticks
        )
    };
    tests.push(TestOutcome {
        name: "command_correlation",
        what: "cross-correlation of the wheel-speed errors with earlier commands",
        statistic: logs.command_s,
        lower: None,
        threshold: thr,
        pass: logs.command_s <= thr,
        dof: Some(dof),
        suggestion: format!(
            "the wheel-speed errors follow the command by {span} (most at {peak}): {delay_hint}"
        ),
    });
    // Whiteness of the encoder residuals.
    let dof = (2 * l).saturating_sub(p).max(1);
    let thr = chi2_threshold(sample(&|r| r.stats.encoder_q), dof as f64, alpha);
    tests.push(TestOutcome {
        name: "encoder_whiteness",
        what: "Ljung-Box of the wheel-speed errors",
        statistic: logs.encoder_q,
        lower: None,
        threshold: thr,
        pass: logs.encoder_q <= thr,
        dof: Some(dof),
        suggestion: "the wheel-speed errors are correlated in time: the motor does not follow the model's lag (a second-order motor, a deadzone, a delay)".into(),
    });
    // Whiteness of the pose innovations.
    let dof = (3 * l).saturating_sub(p).max(1);
    let thr = chi2_threshold(sample(&|r| r.stats.pose_q), dof as f64, alpha);
    tests.push(TestOutcome {
        name: "pose_whiteness",
        what: "Ljung-Box of the pose innovations",
        statistic: logs.pose_q,
        lower: None,
        threshold: thr,
        pass: logs.pose_q <= thr,
        dof: Some(dof),
        suggestion: "the pose errors are correlated in time: the motion or the pose sensor differs from the model (unequal wheels, slip that grows with speed, a late pose sensor)".into(),
    });
    // A bias of the pose innovations in the robot's frame: the heading on its own (unequal
    // wheels turn it), the position (a late pose lags along the track).
    for (name, what, get, dof, suggestion) in [
        (
            "heading_bias",
            "mean heading innovation",
            (&|r: &Replicate| r.stats.heading_bias) as &dyn Fn(&Replicate) -> f64,
            1,
            "the heading drifts where the model does not (unequal wheels: the robot turns on a straight command; a deadzone)",
        ),
        (
            "position_bias",
            "mean position innovation in the robot's frame (along-track, lateral)",
            &|r: &Replicate| r.stats.bias,
            2,
            "the position errors have a mean in the robot's frame (a pose sensor that lags, wheels larger or smaller than the model's)",
        ),
    ] {
        let value = if name == "heading_bias" {
            logs.heading_bias
        } else {
            logs.bias
        };
        let thr = chi2_threshold(sample(get), dof as f64, alpha);
        tests.push(TestOutcome {
            name,
            what,
            statistic: value,
            lower: None,
            threshold: thr,
            pass: value <= thr,
            dof: Some(dof),
            suggestion: suggestion.into(),
        });
    }
    // Heteroscedasticity: innovations that grow with speed faster than the slip's.
    let thr = chi2_threshold(sample(&|r| r.stats.speed), 1.0, alpha);
    tests.push(TestOutcome {
        name: "innovation_speed",
        what: "correlation of the normalized innovation squared with the wheel speed",
        statistic: logs.speed,
        lower: None,
        threshold: thr,
        pass: logs.speed <= thr,
        dof: Some(1),
        suggestion: "the pose errors grow with the wheel speed differently than the model's slip (slip that grows with speed)".into(),
    });
    // Sizes: NIS and the encoder residuals' mean square.
    let n_meas: usize = fit
        .traces
        .iter()
        .map(|t| t.nis.iter().filter(|v| v.is_finite()).count())
        .sum();
    let n_enc: usize = exps.iter().map(|e| 2 * e.enc.len().saturating_sub(1)).sum();
    for (name, what, value, textbook, get, small, large) in [
        (
            "innovation_size",
            "mean normalized innovation squared (3 when the filter's uncertainty is right)",
            logs.nis_mean,
            (3.0, (6.0 / n_meas.max(1) as f64).sqrt()),
            (&|r: &Replicate| r.stats.nis_mean) as &dyn Fn(&Replicate) -> f64,
            "the pose errors are smaller than the model expects: the pose noise or the slip is smaller than assumed (identify the sensors.* noise)",
            "the pose errors are larger than the model expects: more pose noise or slip than assumed, or a motion the model does not have (identify the sensors.* noise)",
        ),
        (
            "encoder_size",
            "mean squared normalized wheel-speed error (1 when the encoder noise is right)",
            logs.encoder_ms,
            (1.0, (2.0 / n_enc.max(1) as f64).sqrt()),
            &|r: &Replicate| r.stats.encoder_ms,
            "the wheel-speed errors are smaller than the encoder noise assumed (identify sensors.enc_angle_noise)",
            "the wheel-speed errors are larger than the encoder noise assumed: the encoders are noisier, in other units, or the motor differs from the model (identify sensors.enc_angle_noise)",
        ),
    ] {
        let (mu, sd) = sample(get).unwrap_or(textbook);
        let (lo, hi) = (mu - z2 * sd, mu + z2 * sd);
        let pass = (lo..=hi).contains(&value);
        tests.push(TestOutcome {
            name,
            what,
            statistic: value,
            lower: Some(lo),
            threshold: hi,
            pass,
            dof: None,
            suggestion: if value < lo { small } else { large }.into(),
        });
    }
    // The noise model: robust against Fisher.
    let ratio = robust_ratio(&fit.std, &fit.robust_std);
    if ratio.is_finite() {
        let thr = match sample(&|r| r.ratio.ln()) {
            Some((mu, sd)) => (mu + z1 * sd).exp(),
            None => 2.0,
        };
        tests.push(TestOutcome {
            name: "robust_vs_fisher",
            what: "largest ratio of the robust (sandwich) to the Fisher standard deviation",
            statistic: ratio,
            lower: None,
            threshold: thr,
            pass: ratio <= thr,
            dof: None,
            suggestion: "the errors do not follow the model's noise: the Fisher intervals are too narrow (read robust_std)".into(),
        });
    }
    // Held-out logs: k-step prediction.
    if let Some(v) = &held_out {
        let value = v.kstep_ms / logs.kstep_ms;
        if value.is_finite() {
            let thr = if calibrated && reps.len() >= 20 {
                let h = reps.len() / 2;
                moments((0..h).map(|i| (reps[h + i].stats.kstep_ms / reps[i].stats.kstep_ms).ln()))
                    .map(|(mu, sd)| (mu + z1 * sd).exp())
                    .unwrap_or(2.0)
            } else {
                2.0
            };
            tests.push(TestOutcome {
                name: "validation",
                what: "held-out against fitted logs: mean squared k-step pose prediction error",
                statistic: value,
                lower: None,
                threshold: thr,
                pass: value <= thr,
                dof: None,
                suggestion: format!(
                    "the model predicts the held-out logs {value:.2}x worse over {} ticks than the logs it was fitted to: it does not carry over",
                    opts.kstep
                ),
            });
        }
    }
    // The data sheet.
    let fitted_noise = [
        (
            "sensors.enc_angle_noise",
            fit.sensors.enc_angle_noise,
            stated.enc_angle_noise,
        ),
        ("sensors.noise_pos", fit.sensors.noise_pos, stated.noise_pos),
        (
            "sensors.noise_angle",
            fit.sensors.noise_angle,
            stated.noise_angle,
        ),
    ];
    for (name, got, sheet) in fitted_noise {
        if !fit.params.iter().any(|p| p.name() == name) || sheet <= 0.0 {
            continue;
        }
        let value = got / sheet;
        let f = opts.noise_factor;
        tests.push(TestOutcome {
            name: match name {
                "sensors.enc_angle_noise" => "encoder_noise_vs_datasheet",
                "sensors.noise_pos" => "position_noise_vs_datasheet",
                _ => "heading_noise_vs_datasheet",
            },
            what: "identified noise over the estimator's stated noise",
            statistic: value,
            lower: Some(1.0 / f),
            threshold: f,
            pass: (1.0 / f..=f).contains(&value),
            dof: None,
            suggestion: format!(
                "{name} is identified at {got:.3e}, {value:.1}x the stated {sheet:.3e}: a misfit absorbed into the noise (a sensor in other units, frozen, or a robot unlike the model)"
            ),
        });
    }
    let pooled_band = |f: &dyn Fn(&Replicate, usize) -> f64, len: usize, offset: usize| {
        (0..len)
            .map(|j| {
                if j + offset == 0 {
                    return f64::NAN;
                }
                sample(&|r| f(r, j))
                    .map(|(_, s)| 2.576 * s)
                    .unwrap_or(f64::NAN)
            })
            .collect::<Vec<f64>>()
    };
    let correlations = Correlations {
        encoder_band: pooled_band(&|r, j| r.stats.encoder_acf[j], l + 1, 0),
        pose_band: pooled_band(&|r, j| r.stats.pose_acf[j], l + 1, 0),
        command_band: band,
        encoder_acf: logs.encoder_acf,
        pose_acf: logs.pose_acf,
        command_xcorr: logs.command_xcorr,
    };
    Ok(ModelCheck {
        model_fits: tests.iter().all(|t| t.pass),
        tests,
        level: opts.level,
        replicates: if calibrated { reps.len() } else { 0 },
        lags: l,
        command_lags: m,
        kstep: opts.kstep,
        correlations,
        note,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_match_tables() {
        assert!((normal_quantile(0.975) - 1.959964).abs() < 1e-5);
        assert!((normal_quantile(0.01) + 2.326348).abs() < 1e-5);
        // chi2(10) 95 %: 18.307; chi2(20) 99 %: 37.566.
        assert!((chi2_quantile(0.95, 10.0) - 18.307).abs() < 0.05);
        assert!((chi2_quantile(0.99, 20.0) - 37.566).abs() < 0.1);
    }

    #[test]
    fn ljung_box_of_white_noise_is_small_and_of_a_walk_large() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(1);
        let x: Vec<f64> = (0..2000).map(|_| rng.random::<f64>() - 0.5).collect();
        let mut c = vec![0.0; 11];
        let mut n = 0;
        lagged(&x, &x, 10, &mut c, &mut n);
        let (q, _) = ljung_box(&c, n);
        assert!(q < chi2_quantile(0.999, 10.0), "{q}");
        let walk: Vec<f64> = x
            .iter()
            .scan(0.0, |s, v| {
                *s = 0.9 * *s + v;
                Some(*s)
            })
            .collect();
        let mut c = vec![0.0; 11];
        let mut n = 0;
        lagged(&walk, &walk, 10, &mut c, &mut n);
        assert!(ljung_box(&c, n).0 > 1000.0);
    }
}

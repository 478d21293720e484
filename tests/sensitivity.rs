//! Exact derivatives against central finite differences with common random numbers (the same
//! seed on both sides, so the draws `xi`, `z` are the same and slip and noise levels enter as
//! `s xi`, `sigma z`).

mod common;

use std::sync::Arc;

use diffsim::params::{Param, PhysParams};
use diffsim::sensitivity::{sensitivities, SensitivityRequest, SENS_METRICS};
use diffsim::{Problem, Sim};

/// The problem with parameter `p` moved by `delta`.
fn moved(base: &Problem, p: Param, delta: f64) -> Arc<Problem> {
    let mut cfg = base.config().clone();
    let mut params = PhysParams::from_config(&cfg);
    *params.get_mut(p) += delta;
    params.apply(&mut cfg);
    Arc::new(Problem::new(cfg).unwrap())
}

fn metrics_and_poses(p: Arc<Problem>, seed: u64) -> (Vec<f64>, Vec<[f64; 3]>) {
    let (log, m) = diffsim::simulate(p, seed).unwrap();
    let poses = log
        .iter()
        .map(|r| [r.pose.x, r.pose.y, r.pose.theta])
        .collect();
    (
        vec![
            m.tracking_cost,
            m.rms_pos,
            m.rms_heading,
            m.final_error,
            m.tracking_cost_legacy,
        ],
        poses,
    )
}

#[test]
fn every_parameter_matches_central_differences() {
    let base = common::problem(common::bundled("feasible"));
    // A first-order motor has no damping ratio (refused below).
    let params: Vec<Param> = Param::ALL
        .into_iter()
        .filter(|p| *p != Param::MotorDamping)
        .collect();
    matches_central_differences(&base, &params, 11);
}

/// With a second-order motor (`robot.motor_damping`) every parameter's derivative, the
/// damping's and the time constant's (its natural frequency) included, matches central
/// differences: the dual numbers go through the motor's matrix exponential (`ad`, `bd`).
#[test]
fn with_a_second_order_motor_every_derivative_matches_central_differences() {
    let base = common::problem(common::bundled("feasible"));
    for zeta in [0.4, 1.5] {
        let mut cfg = base.config().clone();
        cfg.robot.motor_damping = Some(zeta);
        // The ringing motor drives the law's commands past the problem's 150 rad/s: a limit
        // out of reach keeps the clip (a kink central differences cannot see across) inactive.
        cfg.robot.max_wheel_speed = 1000.0;
        let ringing = Arc::new(Problem::new(cfg).unwrap());
        assert_ne!(
            metrics_and_poses(base.clone(), 11).0,
            metrics_and_poses(ringing.clone(), 11).0
        );
        matches_central_differences(&ringing, &Param::ALL, 11);
    }
    // Without one, its derivative is refused, naming it.
    let req = SensitivityRequest {
        params: vec![Param::Kx, Param::MotorDamping],
        gains: None,
        trajectories: false,
    };
    let e = sensitivities(&base, &req, &[1]).unwrap_err();
    assert_eq!(e.field, "params");
    assert!(e.message.contains("robot.motor_damping"), "{e}");
}

/// With an actuation delay (an integer, not differentiated) the other parameters' derivatives
/// still match central differences: the dual-number run delays its commands as the plain one.
#[test]
fn with_an_actuation_delay_the_derivatives_match_central_differences() {
    let base = common::problem(common::bundled("feasible"));
    let mut cfg = base.config().clone();
    cfg.robot.delay_ticks = 3;
    let delayed = Arc::new(Problem::new(cfg).unwrap());
    // The delay changes the run (so the derivatives below are of another trajectory).
    let plain = metrics_and_poses(base.clone(), 11).0;
    let late = metrics_and_poses(delayed.clone(), 11).0;
    assert_ne!(plain, late);
    let params = [
        Param::Kx,
        Param::KpR,
        Param::WheelRadius,
        Param::BaseDiameter,
        Param::TimeConstant,
        Param::SlipR,
        Param::EstWheelRadius,
        Param::EncAngleNoise,
        Param::NoisePos,
    ];
    matches_central_differences(&delayed, &params, 11);
}

/// The exact derivatives of `params` on `base`'s run of `seed` against fourth-order central
/// differences with common random numbers: metrics and the last pose.
fn matches_central_differences(base: &Arc<Problem>, params: &[Param], seed: u64) {
    let req = SensitivityRequest {
        params: params.to_vec(),
        gains: None,
        trajectories: true,
    };
    let sens = &sensitivities(base, &req, &[seed]).unwrap()[0];
    let mut worst_metric: f64 = 0.0;
    let mut worst_pose: f64 = 0.0;
    for (i, &p) in params.iter().enumerate() {
        let v = PhysParams::from_config(base.config()).get(p);
        // A relative step of 3e-4 (smaller steps meet round-off) and the fourth-order central
        // difference (8 (f(h) - f(-h)) - (f(2h) - f(-2h))) / 12h, truncation error O(h^4).
        let h = 3e-4 * v.abs().max(1e-3);
        let (mp, pp) = metrics_and_poses(moved(base, p, h), seed);
        let (mm, pm) = metrics_and_poses(moved(base, p, -h), seed);
        let (mp2, pp2) = metrics_and_poses(moved(base, p, 2.0 * h), seed);
        let (mm2, pm2) = metrics_and_poses(moved(base, p, -2.0 * h), seed);
        let diff4 =
            |fp: f64, fm: f64, fp2: f64, fm2: f64| (8.0 * (fp - fm) - (fp2 - fm2)) / (12.0 * h);
        for m in 0..SENS_METRICS.len() {
            let fd = diff4(mp[m], mm[m], mp2[m], mm2[m]);
            let exact = sens.metrics_jac[i][m];
            let scale = exact.abs().max(1e-6);
            let rel = (fd - exact).abs() / scale;
            assert!(
                rel < 1e-6,
                "d {} / d {}: exact {exact:e}, central difference {fd:e} (rel {rel:e})",
                SENS_METRICS[m],
                p.name()
            );
            worst_metric = worst_metric.max(rel);
        }
        // Poses: the last tick's, relative to the largest sensitivity along the run.
        let n = pp.len() - 1;
        for c in 0..3 {
            let fd = diff4(pp[n][c], pm[n][c], pp2[n][c], pm2[n][c]);
            let exact = sens.poses_jac[n][i][c];
            let scale = sens
                .poses_jac
                .iter()
                .map(|j| j[i][c].abs())
                .fold(1e-6, f64::max);
            let rel = (fd - exact).abs() / scale;
            assert!(
                rel < 1e-6,
                "d pose[{c}] / d {}: exact {exact:e}, central difference {fd:e}",
                p.name()
            );
            worst_pose = worst_pose.max(rel);
        }
    }
    println!("worst relative error: metrics {worst_metric:e}, final pose {worst_pose:e}");
}

#[test]
fn gains_override_and_seeds_give_the_plain_runs() {
    let base = common::problem(common::bundled("random_tracks"));
    let gains = diffsim::Gains {
        kx: 4.0,
        ky: 6.0,
        ktheta: 10.0,
        kp_r: 0.3,
        kp_l: 0.3,
        ki_r: 0.1,
        ki_l: 0.1,
    };
    let req = SensitivityRequest {
        params: vec![Param::Ktheta],
        gains: Some(gains),
        trajectories: false,
    };
    let seeds = [5, 900];
    let out = sensitivities(&base, &req, &seeds).unwrap();
    for (o, &s) in out.iter().zip(&seeds) {
        let mut sim = Sim::new(base.clone(), s);
        sim.set_gains(gains).unwrap();
        let m = sim.run();
        assert_eq!(o.metrics[0], m.tracking_cost);
        assert_eq!(o.metrics[3], m.final_error);
        assert_eq!(o.metrics[4], m.tracking_cost_legacy);
    }
    assert_ne!(out[0].metrics, out[1].metrics);
}

/// The legacy cost (the tuner's `--cost legacy` objective) in the seven gains, where the tuner
/// differentiates it: `tune_benchmark` with its gains overridden, against fourth-order central
/// differences of the plain simulation with the same seed.
#[test]
fn legacy_cost_in_the_gains_matches_central_differences() {
    let base = common::problem(common::bundled("tune_benchmark"));
    let g = [4.0, 6.0, 3.0, 5.0, 5.0, 0.05, 0.05];
    let gains = diffsim::Gains::from_array;
    let params = Param::ALL[..7].to_vec();
    let req = SensitivityRequest {
        params: params.clone(),
        gains: Some(gains(g)),
        trajectories: false,
    };
    let legacy = SENS_METRICS
        .iter()
        .position(|&m| m == "tracking_cost_legacy")
        .unwrap();
    for seed in [2, 17] {
        let sens = &sensitivities(&base, &req, &[seed]).unwrap()[0];
        let cost = |i: usize, d: f64| {
            let mut gi = g;
            gi[i] += d;
            let mut sim = Sim::new(base.clone(), seed);
            sim.set_gains(gains(gi)).unwrap();
            sim.run().tracking_cost_legacy
        };
        assert_eq!(sens.metrics[legacy], cost(0, 0.0));
        for (i, p) in params.iter().enumerate() {
            let h = 3e-4 * g[i];
            let fd = (8.0 * (cost(i, h) - cost(i, -h)) - (cost(i, 2.0 * h) - cost(i, -2.0 * h)))
                / (12.0 * h);
            let exact = sens.metrics_jac[i][legacy];
            let rel = (fd - exact).abs() / exact.abs().max(1e-9);
            assert!(
                rel < 1e-6,
                "seed {seed}: d tracking_cost_legacy / d {}: exact {exact:e}, central difference {fd:e} (rel {rel:e})",
                p.name()
            );
        }
    }
}

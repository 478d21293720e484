//! System identification on simulated experiments: accuracy, calibration of the reported
//! intervals, rank deficiency on a straight line, and independence from the true-state columns.

mod common;

use std::sync::Arc;

use diffsim::identify::{fit, Experiment, FitOptions, IdParam, Sensors};
use diffsim::Problem;

fn sensors(p: &Problem) -> Sensors {
    Sensors::of(p)
}

fn truth(p: &Problem) -> [f64; 4] {
    let r = &p.config().robot;
    [r.wheel_radius, r.base_diameter, r.time_constant, r.slip_r]
}

fn experiment(p: &Arc<Problem>, seed: u64) -> Experiment {
    let (log, _) = diffsim::simulate(p.clone(), seed).unwrap();
    Experiment::from_log(&log)
}

fn opts(p: &Problem) -> FitOptions {
    let e = &p.config().estimator;
    FitOptions {
        params: IdParam::DEFAULT.to_vec(),
        nominal: [e.wheel_radius, e.base_diameter, 0.05, 0.05, 0.05],
        max_iterations: 100,
        max_delay: 0,
    }
}

#[test]
fn a_straight_line_leaves_the_base_unidentified() {
    let base = common::problem(common::bundled("peer_default"));
    let mut cfg = base.config().clone();
    cfg.planner.waypoints = vec![
        diffsim::config::Waypoint {
            x: 0.5,
            y: 0.0,
            heading: None,
        },
        diffsim::config::Waypoint {
            x: 1.0,
            y: 0.0,
            heading: None,
        },
    ];
    cfg.goal = diffsim::config::Waypoint {
        x: 2.0,
        y: 0.0,
        heading: Some(0.0),
    };
    let line = Arc::new(Problem::new(cfg).unwrap());
    let f = fit(&[experiment(&line, 3)], &sensors(&line), &opts(&line)).unwrap();
    assert!(
        f.warnings
            .iter()
            .any(|w| w.starts_with("robot.base_diameter")),
        "{:?}",
        f.warnings
    );
    assert!(!f
        .warnings
        .iter()
        .any(|w| w.starts_with("robot.wheel_radius")));
    let g = fit(&[experiment(&base, 3)], &sensors(&base), &opts(&base)).unwrap();
    assert!(g
        .warnings
        .iter()
        .all(|w| !w.starts_with("robot.base_diameter")));
}

/// `p` with an actuation delay of `d` ticks.
fn delayed(p: &Problem, d: u32) -> Arc<Problem> {
    let mut cfg = p.config().clone();
    cfg.robot.delay_ticks = d;
    Arc::new(Problem::new(cfg).unwrap())
}

/// A robot whose commands arrive 4 ticks late (40 ms at dt = 0.01 s): the profile over 0..=6
/// ticks finds 4, and the other parameters near the truth.
#[test]
fn an_actuation_delay_is_identified_by_its_profile() {
    let base = common::problem(common::bundled("peer_default"));
    assert_eq!(base.config().time_step, 0.01);
    let p = delayed(&base, 4);
    let t = truth(&p);
    let mut o = opts(&p);
    o.params.push(IdParam::DelayTicks);
    o.max_delay = 6;
    // The nominal problem's own delay is 0: the profile must not need it.
    let known = sensors(&base);
    for seed in [3, 4] {
        let f = fit(&[experiment(&p, 2000 + seed)], &known, &o).unwrap();
        assert_eq!(
            f.delay_ticks, 4,
            "seed {seed}: profile {:?}",
            f.delay_profile
        );
        assert_eq!(f.delay_profile.len(), 7);
        let best = f.delay_profile[4];
        assert!(f.delay_profile.iter().all(|&v| v >= best));
        // The continuous parameters only in values/std; the model has the delay.
        assert_eq!(f.params, IdParam::DEFAULT.to_vec());
        assert_eq!(f.values.len(), 4);
        assert_eq!(f.sensors.delay_ticks, 4);
        assert!(f.converged, "seed {seed}: {f:?}");
        for (i, tol) in [(0, 0.01), (1, 0.03), (2, 0.1)] {
            let e = (f.values[i] - t[i]).abs() / t[i];
            assert!(e < tol, "seed {seed}: {:?} off by {e}", IdParam::DEFAULT[i]);
        }
    }
    // Without the delay in the model, the 4-parameter fit misreads it (the case).
    let f = fit(&[experiment(&p, 2003)], &known, &opts(&p)).unwrap();
    assert!((f.values[2] - t[2]).abs() / t[2] > 0.1, "{:?}", f.values);
}

/// On a robot without a delay the profile picks 0, and its fit is the plain 4-parameter fit
/// bit for bit (the delay-0 model is the model without a delay).
#[test]
fn without_a_delay_the_profile_is_the_plain_fit() {
    let p = common::problem(common::bundled("peer_default"));
    let exp = experiment(&p, 1000);
    let plain = fit(std::slice::from_ref(&exp), &sensors(&p), &opts(&p)).unwrap();
    assert_eq!(plain.delay_ticks, 0);
    assert!(plain.delay_profile.is_empty());
    let mut o = opts(&p);
    o.params.push(IdParam::DelayTicks);
    o.max_delay = 2;
    let f = fit(&[exp], &sensors(&p), &o).unwrap();
    assert_eq!(f.delay_ticks, 0, "{:?}", f.delay_profile);
    assert_eq!(f.values, plain.values);
    assert_eq!(f.std, plain.std);
    assert_eq!(f.delay_profile[0], plain.nll);
    // A delay alone, named twice, or a profile past the schema's range is refused.
    for (params, max) in [
        (vec![IdParam::DelayTicks], 2),
        (
            vec![
                IdParam::WheelRadius,
                IdParam::DelayTicks,
                IdParam::DelayTicks,
            ],
            2,
        ),
        (vec![IdParam::WheelRadius, IdParam::DelayTicks], 11),
    ] {
        let o = FitOptions {
            params,
            max_delay: max,
            ..opts(&p)
        };
        assert!(fit(&[experiment(&p, 1000)], &sensors(&p), &o).is_err());
    }
}

/// `p` with a second-order motor of damping ratio `zeta`.
fn ringing(p: &Problem, zeta: f64) -> Arc<Problem> {
    let mut cfg = p.config().clone();
    cfg.robot.motor_damping = Some(zeta);
    Arc::new(Problem::new(cfg).unwrap())
}

/// A robot whose motors ring (a second-order motor, damping 0.5 and 0.3): with
/// `robot.motor_damping` among the parameters the fit recovers the damping, the time constant
/// (the natural frequency), radius and base; the first-order model misreads the ringing as
/// slip. The model's damping starts generic, not from the problem (the nominal one is first
/// order).
#[test]
fn a_second_order_motor_is_identified_with_its_damping() {
    let base = common::problem(common::bundled("peer_default"));
    let known = sensors(&base);
    assert_eq!(known.motor_damping, None);
    let mut five = opts(&base);
    five.params.push(IdParam::MotorDamping);
    for (zeta, seed) in [(0.5, 3), (0.3, 4)] {
        let p = ringing(&base, zeta);
        let t = truth(&p);
        let exp = experiment(&p, 3000 + seed);
        let f = fit(std::slice::from_ref(&exp), &known, &five).unwrap();
        assert!(f.converged, "zeta {zeta}: {f:?}");
        assert_eq!(f.params[4], IdParam::MotorDamping);
        assert_eq!(f.sensors.motor_damping, Some(f.values[4]));
        let e = (f.values[4] - zeta).abs() / zeta;
        assert!(e < 0.03, "zeta {zeta}: damping {} off by {e}", f.values[4]);
        for (i, tol) in [(0, 0.01), (1, 0.03), (2, 0.03)] {
            let e = (f.values[i] - t[i]).abs() / t[i];
            assert!(e < tol, "zeta {zeta}: {:?} off by {e}", IdParam::DEFAULT[i]);
        }
        assert!((f.values[3] - t[3]).abs() < 0.05, "{:?}", f.values);
        // The damping known (the problem's), not fitted: the 4-parameter fit of the same
        // data is as good.
        let k = fit(std::slice::from_ref(&exp), &sensors(&p), &opts(&p)).unwrap();
        assert_eq!(k.sensors.motor_damping, Some(zeta));
        assert!((k.values[3] - t[3]).abs() < 0.05, "{:?}", k.values);
        // The first-order model reads the ringing as slip.
        let f4 = fit(&[exp], &known, &opts(&p)).unwrap();
        assert_eq!(f4.sensors.motor_damping, None);
        assert!(f4.values[3] > 3.0 * t[3], "zeta {zeta}: {:?}", f4.values);
    }
}

/// Experiment design ranks by a damping ratio on a problem with a second-order motor (it is
/// informative: a few percent), and refuses it, naming it, on a first-order one.
#[test]
fn design_ranks_a_motor_damping_only_where_the_motor_has_one() {
    use diffsim::design::{candidate, Criterion, Prior};
    let base = common::problem(common::bundled("peer_default"));
    let mut params = IdParam::DEFAULT.to_vec();
    params.push(IdParam::MotorDamping);
    let c = candidate(
        &ringing(&base, 0.5),
        &params,
        &[1],
        Criterion::D,
        &Prior::default(),
    );
    let c = c.unwrap();
    assert!(c.rel_std[4] > 0.0 && c.rel_std[4] < 0.05, "{:?}", c.rel_std);
    let e = candidate(&base, &params, &[1], Criterion::D, &Prior::default()).unwrap_err();
    assert_eq!(e.field, "params");
    assert!(e.message.contains("robot.motor_damping"), "{e}");
}

#[test]
fn peer_setup_is_identified_accurately_and_calibrated() {
    let p = common::problem(common::bundled("peer_default"));
    let t = truth(&p);
    let n = 60;
    let mut errs = vec![vec![]; 4];
    let mut covered = [0usize; 4];
    let mut values = vec![vec![]; 4];
    let mut stds = vec![vec![]; 4];
    for seed in 0..n {
        let f = fit(&[experiment(&p, 1000 + seed)], &sensors(&p), &opts(&p)).unwrap();
        assert!(f.converged, "seed {seed}: {f:?}");
        for i in 0..4 {
            let e = (f.values[i] - t[i]) / t[i];
            errs[i].push(e.abs());
            values[i].push(f.values[i]);
            stds[i].push(f.std[i]);
            if (f.values[i] - t[i]).abs() <= 1.96 * f.std[i] {
                covered[i] += 1;
            }
        }
    }
    for e in &mut errs {
        e.sort_by(f64::total_cmp);
    }
    let med: Vec<f64> = errs.iter().map(|e| e[n as usize / 2]).collect();
    println!("median relative errors r, L, tau, slip: {med:?}; coverage {covered:?} of {n}");
    assert!(med[0] < 0.005 && med[1] < 0.015 && med[2] < 0.05, "{med:?}");
    // 95 % intervals over 60 experiments: the coverage's standard error is 2.8 points, so
    // 85 % (slip: 80 %, its likelihood treats the uniform slip as Gaussian) fails on real
    // miscalibration, not on chance. The full benchmark (200 experiments per setup) is in the
    // README.
    for (i, c) in covered.iter().enumerate() {
        let floor = if i == 3 { 0.8 } else { 0.85 };
        assert!(
            *c as f64 >= floor * n as f64,
            "coverage of {:?}: {c}/{n}",
            IdParam::DEFAULT[i]
        );
    }
    // Efficient and honest: the reported standard deviations match the spread of the
    // estimates over the experiments (within a factor 1.5 either way).
    for i in 0..3 {
        let mean = values[i].iter().sum::<f64>() / n as f64;
        let var = values[i].iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        let spread = var.sqrt();
        let reported = stds[i].iter().sum::<f64>() / n as f64;
        println!(
            "{:?}: empirical std {spread:e}, mean reported {reported:e}",
            IdParam::DEFAULT[i]
        );
        assert!(
            reported < 1.5 * spread && spread < 1.5 * reported,
            "{:?}: empirical {spread:e}, reported {reported:e}",
            IdParam::DEFAULT[i]
        );
    }
}

/// Sensors noisier than the estimator's data sheet says (a `sensors:` section): the noise
/// levels are identified with the robot, their intervals cover the truth, and the robot
/// estimates stay accurate.
#[test]
fn sensor_noise_is_identified_from_the_innovations() {
    let base = common::problem(common::bundled("peer_default"));
    let mut cfg = base.config().clone();
    let e = cfg.estimator.clone();
    let truth_noise = [
        2.0 * e.enc_angle_noise,
        3.0 * e.noise_pos.max(0.003),
        1.5 * e.noise_angle,
    ];
    cfg.sensors = Some(diffsim::SensorsConfig {
        enc_angle_noise: Some(truth_noise[0]),
        noise_pos: Some(truth_noise[1]),
        noise_angle: Some(truth_noise[2]),
    });
    let p = Arc::new(Problem::new(cfg).unwrap());
    // The known (data sheet) noise is the estimator's; the truth is the section's.
    let (known, true_sensors) = (Sensors::of(&p), Sensors::true_of(&p));
    assert_eq!(known.noise_pos, e.noise_pos);
    assert_eq!(
        [
            true_sensors.enc_angle_noise,
            true_sensors.noise_pos,
            true_sensors.noise_angle
        ],
        truth_noise
    );
    let mut params = IdParam::DEFAULT.to_vec();
    params.extend(IdParam::NOISE);
    let o = FitOptions { params, ..opts(&p) };
    let n = 20;
    let mut covered = [0usize; 3];
    for seed in 0..n {
        let exps = [experiment(&p, 500 + seed), experiment(&p, 900 + seed)];
        let f = fit(&exps, &sensors(&p), &o).unwrap();
        assert!(f.converged, "seed {seed}: {f:?}");
        let fitted = [
            f.sensors.enc_angle_noise,
            f.sensors.noise_pos,
            f.sensors.noise_angle,
        ];
        for i in 0..3 {
            assert_eq!(fitted[i], f.values[4 + i]);
            let rel = (fitted[i] - truth_noise[i]).abs() / truth_noise[i];
            assert!(
                rel < 0.2,
                "seed {seed} noise {i}: {} vs {}",
                fitted[i],
                truth_noise[i]
            );
            if (fitted[i] - truth_noise[i]).abs() <= 1.96 * f.std[4 + i] {
                covered[i] += 1;
            }
        }
        let t = truth(&p);
        assert!((f.values[0] - t[0]).abs() / t[0] < 0.02, "{f:?}");
    }
    println!("noise coverage {covered:?} of {n}");
    assert!(covered.iter().all(|c| *c >= 16), "{covered:?} of {n}");
}

/// Sequential c-optimal design: a candidate's C-score is `-ln g^T (F_prior + F_c)^-1 g`
/// (checked against a plain inverse), its variances before and after are the prior's and the
/// posterior's, and a bad prior or a missing gradient is an error naming it.
#[test]
fn c_optimal_design_scores_the_posterior_variance_of_the_cost() {
    use diffsim::design::{candidate, Criterion, Prior};
    let p = common::problem(common::bundled("peer_default"));
    let mut params = IdParam::DEFAULT.to_vec();
    params.extend(IdParam::NOISE);
    let n = params.len();
    let first = candidate(&p, &params, &[1, 2], Criterion::D, &Prior::default()).unwrap();
    let prior = first.fim.clone();
    let g: Vec<f64> = (0..n).map(|i| 1.0 + i as f64).collect();
    let ctx = Prior {
        fim: Some(prior.clone()),
        gradient: Some(g.clone()),
    };
    let c = candidate(&p, &params, &[3, 4], Criterion::C, &ctx).unwrap();
    let gv = nalgebra::DVector::from_vec(g.clone());
    let var = |f: &nalgebra::DMatrix<f64>| {
        (gv.transpose() * f.clone().try_inverse().unwrap() * &gv)[(0, 0)]
    };
    let after = var(&(&prior + &c.fim));
    let before = var(&prior);
    assert!(after < before, "{after} {before}");
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
    assert!(
        rel(c.score, -after.ln()) < 1e-6,
        "{} vs {}",
        c.score,
        -after.ln()
    );
    assert!(rel(c.variance_after.unwrap(), after) < 1e-6);
    assert!(rel(c.variance_before.unwrap(), before) < 1e-6);

    let no_grad = Prior {
        fim: Some(prior.clone()),
        gradient: None,
    };
    let e = candidate(&p, &params, &[3], Criterion::C, &no_grad).unwrap_err();
    assert_eq!(e.field, "cost_gradient", "{e}");
    let small = Prior {
        fim: Some(nalgebra::DMatrix::identity(2, 2)),
        gradient: None,
    };
    let e = candidate(&p, &params, &[3], Criterion::D, &small).unwrap_err();
    assert_eq!(e.field, "prior", "{e}");
    let mut bad = prior.clone();
    bad[(0, 0)] = f64::NAN;
    let nan = Prior {
        fim: Some(bad),
        gradient: Some(g),
    };
    let e = candidate(&p, &params, &[3], Criterion::C, &nan).unwrap_err();
    assert_eq!(e.field, "prior", "{e}");
}

/// `e` with the pose measurement of every tick but each `every`-th (from tick `first`) made
/// missing (all three NaN), as a pose sensor slower than the control loop logs it.
fn thinned(e: &Experiment, every: usize, first: usize) -> Experiment {
    let nan = diffsim::math::Pose::new(f64::NAN, f64::NAN, f64::NAN);
    let mut out = e.clone();
    for (k, z) in out.meas.iter_mut().enumerate() {
        if k < first || !(k - first).is_multiple_of(every) {
            *z = nan;
        }
    }
    out
}

/// A pose sensor at half and a fifth of the control rate: the same log with its measurements
/// thinned is identified near the truth, each tick without a measurement predicted only (no
/// innovation, not counted), and the Fisher standard deviations of what the poses carry grow
/// as measurements are removed.
#[test]
fn a_log_with_missing_measurements_is_identified_and_less_certain() {
    use diffsim::identify::evaluate;
    let p = common::problem(common::bundled("peer_default"));
    let t = truth(&p);
    let full = experiment(&p, 7);
    let n = full.cmd.len();
    let mut stds = Vec::new();
    for every in [1, 2, 5] {
        let e = thinned(&full, every, 0);
        let f = fit(std::slice::from_ref(&e), &sensors(&p), &opts(&p)).unwrap();
        assert!(f.converged, "1 in {every}: {f:?}");
        let rel: Vec<f64> = (0..4).map(|i| (f.values[i] - t[i]).abs() / t[i]).collect();
        println!(
            "1 in {every} measured: relative errors {rel:?}, std {:?}",
            f.std
        );
        assert!(
            rel[0] < 0.01 && rel[1] < 0.03 && rel[2] < 0.1,
            "1 in {every}: {rel:?}"
        );
        for (i, t) in t.iter().enumerate() {
            assert!(
                (f.values[i] - t).abs() <= 3.0 * f.std[i],
                "1 in {every}: {:?} {} +- {} vs {t}",
                IdParam::DEFAULT[i],
                f.values[i],
                f.std[i],
            );
        }
        // The trace: an innovation exactly on the measured ticks after the first.
        let tr = &f.traces[0];
        assert_eq!(tr.innovation.len(), n);
        for k in 0..n {
            let has = k > 0 && k.is_multiple_of(every);
            assert_eq!(tr.innovation[k][0].is_finite(), has, "tick {k}");
            assert_eq!(tr.innovation_std[k][2].is_finite(), has, "tick {k}");
            assert_eq!(tr.predicted[k].x.is_finite(), k > 0, "tick {k}");
        }
        // Two encoder readings a tick, three numbers a measured tick after the first.
        let measured = (n - 1) / every + 1;
        let ev = evaluate(&[e], &f.sensors, &f.model, None);
        assert_eq!(ev.count, 2 * n + 3 * (measured - 1));
        stds.push(f.std.clone());
    }
    // Radius, base and slip are seen through the poses: fewer poses, less known.
    for i in [0, 1, 3] {
        assert!(
            stds[0][i] < stds[1][i] && stds[1][i] < stds[2][i],
            "{:?}: std at 100 %, 50 %, 20 % measured: {} {} {}",
            IdParam::DEFAULT[i],
            stds[0][i],
            stds[1][i],
            stds[2][i]
        );
    }
}

/// Ticks before the first measurement: the motors and encoders run from tick 0, the pose
/// filter starts at the first measured tick; nothing is predicted before it.
#[test]
fn the_filter_starts_at_the_first_measured_tick() {
    let p = common::problem(common::bundled("peer_default"));
    let e = thinned(&experiment(&p, 8), 2, 9);
    let f = fit(std::slice::from_ref(&e), &sensors(&p), &opts(&p)).unwrap();
    assert!(f.converged, "{f:?}");
    let tr = &f.traces[0];
    assert!(tr.predicted[..=9].iter().all(|z| z.x.is_nan()));
    assert!(tr.predicted[10..].iter().all(|z| z.x.is_finite()));
    assert!(tr.innovation[..=10].iter().all(|y| y[0].is_nan()));
    assert!(tr.innovation[11][0].is_finite() && tr.innovation[12][0].is_nan());
    assert_eq!(tr.motor.len(), e.cmd.len());
    let t = truth(&p);
    assert!((f.values[0] - t[0]).abs() / t[0] < 0.01, "{f:?}");
}

/// Only a whole measurement may be missing, commands and encoders never, and a log needs a
/// few measured ticks: errors name the log, the row and the column.
#[test]
fn partly_missing_rows_and_logs_without_measurements_are_refused() {
    let p = common::problem(common::bundled("peer_default"));
    let full = experiment(&p, 9);
    let refused = |e: Experiment| {
        let err = fit(&[e], &sensors(&p), &opts(&p)).unwrap_err();
        assert_eq!(err.field, "logs[0]", "{err}");
        err.message
    };
    let mut e = full.clone();
    e.meas[12].y = f64::NAN;
    let m = refused(e);
    assert!(m.contains("row 12") && m.contains("meas_y is NaN"), "{m}");
    let mut e = thinned(&full, 2, 0);
    e.meas[13].theta = 0.1; // meas_x, meas_y NaN, meas_theta not
    let m = refused(e);
    assert!(m.contains("row 13") && m.contains("meas_x is NaN"), "{m}");
    let mut e = full.clone();
    e.meas[14].x = f64::INFINITY;
    let m = refused(e);
    assert!(m.contains("row 14: meas_x is inf"), "{m}");
    for (col, set) in [
        (
            "ur_cmd",
            (|e: &mut Experiment| e.cmd[5].r = f64::NAN) as fn(&mut Experiment),
        ),
        ("ul_hat", |e: &mut Experiment| e.enc[5].l = f64::NAN),
    ] {
        let mut e = thinned(&full, 5, 0);
        set(&mut e);
        let m = refused(e);
        assert!(m.contains(&format!("row 5: {col} is NaN")), "{m}");
    }
    let m = refused(thinned(&full, full.cmd.len(), full.cmd.len()));
    assert!(m.contains("none of its") && m.contains("at least 3"), "{m}");
    let m = refused(thinned(&full, full.cmd.len() - 1, 0));
    assert!(m.contains("only 2 of its"), "{m}");
}

/// The model check: a robot of the model's structure passes; one whose commands arrive 4
/// ticks late fails (the cross-correlation with the commands first), and with the delay
/// known to the model it passes again. Thresholds from the bootstrap, reproducible.
#[test]
fn the_model_check_tells_a_delay_the_model_lacks() {
    use diffsim::check::{check, CheckOptions};
    use std::sync::atomic::AtomicBool;
    let base = common::problem(common::bundled("peer_default"));
    let late = delayed(&base, 4);
    let known = sensors(&base);
    let o = opts(&base);
    let run = |p: &Arc<Problem>, s: &Sensors| {
        let exps = [experiment(p, 2101)];
        let f = fit(&exps, s, &o).unwrap();
        let c = CheckOptions::default();
        check(
            &f,
            std::slice::from_ref(&base),
            &exps,
            &[],
            s,
            &c,
            &AtomicBool::new(false),
        )
        .unwrap()
    };
    let own = run(&base, &known);
    assert!(own.model_fits, "{:?}", own.failures());
    assert_eq!(own.replicates, CheckOptions::default().replicates);
    assert_eq!(own.tests, run(&base, &known).tests, "the same check twice");
    let bad = run(&late, &known);
    assert!(!bad.model_fits);
    let first = bad.tests.iter().find(|t| !t.pass).unwrap();
    assert_eq!(first.name, "command_correlation");
    assert!(
        bad.warning().unwrap().contains("actuation delay"),
        "{:?}",
        bad.warning()
    );
    let with_delay = Sensors {
        delay_ticks: 4,
        ..known
    };
    let cleared = run(&late, &with_delay);
    assert!(cleared.model_fits, "{:?}", cleared.failures());
}

//! The onboard stack alone, fed a simulation's own readings: the same commands bit for bit.

mod common;

use std::sync::Arc;

use common::{bundled, problem};
use diffsim::{Command, Onboard, OnboardError, Pose, Problem, Readings, Sim, Wheels};

/// Every bundled problem's name.
fn bundled_names() -> Vec<String> {
    let dir = bundled("empty").parent().unwrap().to_path_buf();
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| {
            let name = e.unwrap().file_name().into_string().unwrap();
            name.strip_suffix(".yaml").map(str::to_string)
        })
        .collect();
    names.sort();
    assert!(names.len() >= 11, "{names:?}");
    names
}

/// The caller's command of tick `k` in `mode` (0: the law, 1: a residual, 2: wheels).
fn command(mode: u8, k: usize) -> Command {
    let w = Wheels::new((k as f64 * 0.37).sin() * 6.0, (k as f64 * 0.11).cos() * 6.0);
    match mode {
        0 => Command::Controller,
        1 => Command::Residual(w),
        _ => Command::Wheels(w),
    }
}

#[test]
fn fed_a_simulations_readings_it_gives_its_commands_bit_for_bit() {
    for name in bundled_names() {
        let base = problem(bundled(&name));
        for seed in [0, 5] {
            let task = base.episode(seed);
            for mode in 0..3 {
                let mut sim = Sim::new(task.clone(), seed);
                let mut board = Onboard::new(task.clone()).unwrap();
                while !sim.done() {
                    let k = sim.k();
                    let rec = *sim.tick(command(mode, k)).unwrap();
                    let readings = Readings {
                        encoders: rec.u_hat,
                        pose: Some(rec.meas),
                    };
                    let c = board.step(&readings, command(mode, k)).unwrap();
                    assert_eq!(c.wheels, rec.cmd, "{name} seed {seed} mode {mode} tick {k}");
                    let r = board.record(&readings, c);
                    assert_eq!(r.est, rec.est);
                    assert_eq!(r.hat_post, rec.hat_post);
                    assert_eq!(r.integrators, (rec.pi.ir, rec.pi.il));
                }
                assert!(board.done());
            }
        }
    }
}

#[test]
fn a_tick_without_a_measurement_predicts_and_still_commands() {
    let p = problem(bundled("feasible"));
    let mut board = Onboard::new(p.clone()).unwrap();
    let mut with = Onboard::new(p).unwrap();
    let enc = Wheels::new(10.0, 9.0);
    for k in 0..50 {
        let truth = Pose::new(0.001 * k as f64, 0.0, 0.0);
        // A pose sensor at a fifth of the loop's rate.
        let pose = (k % 5 == 0).then_some(truth);
        let c = board
            .step(
                &Readings {
                    encoders: enc,
                    pose,
                },
                Command::Controller,
            )
            .unwrap();
        assert!(c.wheels.r.is_finite() && c.wheels.l.is_finite());
        with.step(
            &Readings {
                encoders: enc,
                pose: Some(truth),
            },
            Command::Controller,
        )
        .unwrap();
    }
    // The filter without most measurements is less certain than with all of them.
    assert!(board.covariance()[(0, 0)] > with.covariance()[(0, 0)]);
}

#[test]
fn bad_readings_a_finished_run_and_a_randomized_problem_are_refused() {
    let p = problem(bundled("feasible"));
    let mut board = Onboard::new(p.clone()).unwrap();
    let nan = Readings {
        encoders: Wheels::new(f64::NAN, 0.0),
        pose: None,
    };
    assert!(matches!(
        board.step(&nan, Command::Controller).unwrap_err(),
        OnboardError::NonFinite("encoders[0]", v) if v.is_nan()
    ));
    let inf = Readings {
        encoders: Wheels::ZERO,
        pose: Some(Pose::new(0.0, 0.0, f64::INFINITY)),
    };
    assert!(board
        .step(&inf, Command::Controller)
        .unwrap_err()
        .to_string()
        .starts_with("measurement[2]: must be finite"));
    assert_eq!(board.k(), 0, "a refused step changes nothing");
    let ok = Readings {
        encoders: Wheels::ZERO,
        pose: None,
    };
    let bad_cmd = Command::Wheels(Wheels::new(0.0, f64::NAN));
    assert!(board
        .step(&ok, bad_cmd)
        .unwrap_err()
        .to_string()
        .starts_with("wheel_cmd[1]"));
    assert_eq!(board.k(), 0);
    while !board.done() {
        board.step(&ok, Command::Controller).unwrap();
    }
    assert_eq!(
        board.step(&ok, Command::Controller).unwrap_err(),
        OnboardError::Done(p.n_ticks())
    );
    let r = Onboard::new(problem(bundled("random_tracks"))).unwrap_err();
    assert_eq!(r.field, "problem");
    // A drawn task runs.
    let task: Arc<Problem> = problem(bundled("random_tracks")).episode(3);
    assert!(Onboard::new(task).is_ok());
}

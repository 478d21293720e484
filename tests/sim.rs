//! The simulator as a whole: seeds, commands, the bundled problems.

mod common;

use std::sync::Arc;

use common::{bundled, data, problem};
use diffsim::{Command, Gains, Problem, Sim, SimError, Wheels};

const BUNDLED: [&str; 7] = [
    "empty",
    "ideal",
    "feasible",
    "figure_eight",
    "dead_reckoning",
    "obstacles",
    "tune_benchmark",
];

#[test]
fn one_seed_gives_one_episode() {
    let p = problem(bundled("empty"));
    let run = |seed| {
        let mut s = Sim::new(p.clone(), seed);
        s.enable_log().unwrap();
        s.run();
        s.log()
            .unwrap()
            .iter()
            .map(|r| r.values())
            .collect::<Vec<_>>()
    };
    let a = run(42);
    let b = run(42);
    assert_eq!(a.len(), 501);
    // Bit for bit (NaN-free for the EKF).
    assert!(a
        .iter()
        .flatten()
        .zip(b.iter().flatten())
        .all(|(x, y)| x.to_bits() == y.to_bits()));
    assert_ne!(a, run(43));
    // reset() gives the same episode as a fresh Sim.
    let mut s = Sim::new(p.clone(), 1);
    s.run();
    s.reset(42);
    s.enable_log().unwrap();
    s.run();
    let c: Vec<_> = s.log().unwrap().iter().map(|r| r.values()).collect();
    assert_eq!(a, c);
}

#[test]
fn ticks_end_with_an_error_and_commands_are_checked() {
    let p = problem(bundled("ideal"));
    let mut s = Sim::new(p.clone(), 0);
    assert_eq!(s.k(), 0);
    assert_eq!(s.t(), 0.0);
    let n = p.n_ticks();
    for _ in 0..n {
        s.tick(Command::Controller).unwrap();
    }
    assert!(s.done());
    assert_eq!(s.tick(Command::Controller).unwrap_err(), SimError::Done(n));
    s.reset(0);
    let err = s
        .tick(Command::Wheels(Wheels::new(f64::NAN, 0.0)))
        .unwrap_err();
    assert!(matches!(err, SimError::NonFiniteCommand(..)));
    assert_eq!(s.k(), 0, "a refused tick does not advance");
}

/// Two simulations of `p` with `seed`, stepped by `step` until the first is done; returns the
/// second.
fn lockstep(p: &Arc<Problem>, seed: u64, mut step: impl FnMut(&mut Sim, &mut Sim)) -> Sim {
    let (mut a, mut b) = (Sim::new(p.clone(), seed), Sim::new(p.clone(), seed));
    while !a.done() {
        step(&mut a, &mut b);
    }
    b
}

#[test]
fn zero_residual_is_the_controller_and_wheel_commands_replace_it() {
    let p = problem(bundled("feasible"));
    lockstep(&p, 5, |a, b| {
        let ra = *a.tick(Command::Controller).unwrap();
        let rb = *b.tick(Command::Residual(Wheels::ZERO)).unwrap();
        assert_eq!(ra.values().map(f64::to_bits), rb.values().map(f64::to_bits));
    });
    // Full wheel commands: clipped to the limit, integrators untouched.
    let mut c = Sim::new(p.clone(), 5);
    let rec = *c.tick(Command::Wheels(Wheels::new(1e9, -1e9))).unwrap();
    let lim = p.config().robot.max_wheel_speed;
    assert_eq!(rec.cmd, Wheels::new(lim, -lim));
    assert_eq!((rec.pi.ir, rec.pi.il), (0.0, 0.0));
    // Spinning on the spot: the heading turns, the position barely moves.
    for _ in 0..50 {
        c.tick(Command::Wheels(Wheels::new(20.0, -20.0))).unwrap();
    }
    assert!(c.pose().theta.abs() > 0.5);
}

#[test]
fn gains_change_the_episode_and_are_validated() {
    let p = problem(bundled("feasible"));
    let mut s = Sim::new(p.clone(), 3);
    let base = s.run();
    let mut g = p.gains().to_array();
    g[0] = 0.5;
    s.reset(3);
    s.set_gains(Gains::from_array(g)).unwrap();
    let other = s.run();
    assert_ne!(base.tracking_cost, other.tracking_cost);
    g[2] = f64::NAN;
    let err = s.set_gains(Gains::from_array(g)).unwrap_err();
    assert_eq!(err.field, "gains.ktheta");
    // The gains are kept across reset, and Problem::with_gains gives the same run.
    let q = Arc::new(p.with_gains(s.gains()).unwrap());
    assert_eq!(Sim::new(q, 3).run(), other);
}

#[test]
fn every_bundled_problem_runs_and_stays_clear_of_its_obstacles() {
    for name in BUNDLED {
        let p = problem(bundled(name));
        let m = Sim::new(p.clone(), 0).run();
        assert_eq!(m.ticks, p.n_ticks(), "{name}");
        assert!(m.tracking_cost.is_finite(), "{name}");
        // The reference itself keeps the robot's disc clear of obstacles and bounds.
        let radius = p.robot_radius();
        for s in p.reference().samples() {
            assert!(
                !p.world().collides(s.x, s.y, radius),
                "{name}: reference collides at {s:?}"
            );
        }
    }
    // The noise-free bundled problem is the golden case.
    let ideal = Problem::from_path(bundled("ideal")).unwrap();
    let golden = Problem::from_path(data("empty_ideal.yaml")).unwrap();
    assert_eq!(ideal.reference(), golden.reference());
}

#[test]
fn collisions_are_reported_per_tick() {
    // Veer right into the first box of the obstacle problem.
    let p = problem(bundled("obstacles"));
    let mut s = Sim::new(p.clone(), 0);
    let mut first = None;
    for k in 0..300 {
        let rec = *s.tick(Command::Wheels(Wheels::new(30.0, 31.0))).unwrap();
        if rec.collided && first.is_none() {
            first = Some(k);
        }
    }
    let k = first.expect("the robot hits something");
    assert!(k > 0);
    assert!(s.metrics().collided);
    // The default controller on this problem does not collide.
    assert!(!Sim::new(p, 0).run().collided);
}

#[test]
fn preparing_the_estimator_early_changes_nothing() {
    let p = problem(bundled("empty"));
    let mut b = lockstep(&p, 9, |a, b| {
        b.prepare();
        let seen = *b.seen();
        b.prepare(); // idempotent
        let ra = *a.tick(Command::Controller).unwrap();
        let rb = *b.tick(Command::Controller).unwrap();
        assert_eq!(ra.values().map(f64::to_bits), rb.values().map(f64::to_bits));
        // What prepare() showed is what the controller then used.
        assert_eq!(seen.estimate, rb.est);
        assert_eq!(seen.u_hat, rb.u_hat);
    });
    b.prepare();
    assert!(b.done());
}

#[test]
fn logs_have_a_size_limit() {
    let mut cfg = Problem::from_path(bundled("ideal"))
        .unwrap()
        .config()
        .clone();
    cfg.sim_time = 30_000.0;
    let p = Arc::new(Problem::new(cfg).unwrap());
    let mut s = Sim::new(p, 0);
    assert_eq!(s.enable_log(), Err(SimError::LogTooLong(3_000_001)));
    assert!(!s.is_logging());
}

#[test]
fn a_randomized_episode_is_the_problem_its_config_describes() {
    // The episode reuses the reference its track was checked with; planning its config from
    // scratch gives the same problem.
    let p = problem(bundled("random_tracks"));
    for seed in 0..20 {
        let ep = p.episode(seed);
        assert!(!ep.is_randomized());
        let replanned = Problem::new(ep.config().clone()).unwrap();
        assert_eq!(*ep, replanned, "seed {seed}");
    }
}

#[test]
fn random_tracks_have_no_cusps_that_stretch_them_to_hours() {
    // A sharp peak of the wheel-speed need between the feasibility grid's points used to
    // stretch the track's time instead of rejecting it: seed 7,000,000,306 ran for 7199 s.
    let p = problem(bundled("random_tracks"));
    let ep = p.episode(7_000_000_306);
    assert!(ep.config().sim_time < 60.0, "{}", ep.config().sim_time);
    // Every task of a stretch of seeds stays within a few times the median length.
    let times: Vec<f64> = (7_000_000_000..7_000_001_000u64)
        .map(|s| p.episode(s).config().sim_time)
        .collect();
    let longest = times.iter().cloned().fold(0.0, f64::max);
    assert!(longest < 40.0, "longest task {longest} s");
}

/// The sensors' true noise (`sensors:`) is what the measurements are drawn with; the filter
/// keeps its own assumed noise, and a section that repeats the estimator's values changes
/// nothing.
#[test]
fn a_sensors_section_sets_the_true_noise_and_leaves_the_filter_its_own() {
    let base = problem(bundled("empty"));
    let with = |sensors: diffsim::SensorsConfig| {
        let mut c = base.config().clone();
        c.sensors = Some(sensors);
        Arc::new(Problem::new(c).unwrap())
    };
    let log = |p: &Arc<Problem>| {
        let mut s = Sim::new(p.clone(), 7);
        s.enable_log().unwrap();
        s.run();
        s.log().unwrap().to_vec()
    };
    let e = &base.config().estimator;
    let same = with(diffsim::SensorsConfig {
        noise_pos: Some(e.noise_pos),
        noise_angle: Some(e.noise_angle),
        enc_angle_noise: Some(e.enc_angle_noise),
    });
    let values = |l: &[diffsim::TickRecord]| l.iter().map(|r| r.values()).collect::<Vec<_>>();
    assert_eq!(values(&log(&base)), values(&log(&same)));

    // Ten times the heading noise, as measured against the true pose the sensor saw (the pose
    // after the previous tick).
    let noisy = with(diffsim::SensorsConfig {
        noise_angle: Some(10.0 * e.noise_angle),
        ..Default::default()
    });
    let heading_noise = |l: &[diffsim::TickRecord]| {
        let d: Vec<f64> = l
            .windows(2)
            .map(|w| {
                (w[1].meas.theta - w[0].pose.theta + std::f64::consts::PI)
                    .rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI
            })
            .collect();
        (d.iter().map(|x| x * x).sum::<f64>() / d.len() as f64).sqrt()
    };
    let (a, b) = (heading_noise(&log(&base)), heading_noise(&log(&noisy)));
    assert!(
        (a / e.noise_angle - 1.0).abs() < 0.15,
        "{a} vs {}",
        e.noise_angle
    );
    assert!((b / (10.0 * e.noise_angle) - 1.0).abs() < 0.15, "{b}");
    // The filter still assumes its own R: its covariance after the first update is the same.
    assert_eq!(log(&base)[0].p, log(&noisy)[0].p);
    // Validated by name, and written back out.
    let mut c = base.config().clone();
    c.sensors = Some(diffsim::SensorsConfig {
        noise_pos: Some(-1.0),
        ..Default::default()
    });
    let err = Problem::new(c).unwrap_err();
    assert_eq!(err.field, "sensors.noise_pos", "{err}");
    let text = noisy.config().to_yaml();
    assert!(text.contains("sensors:"), "{text}");
    assert_eq!(
        Problem::from_yaml_str(&text).unwrap().config(),
        noisy.config()
    );
}

#[test]
fn the_tracking_cost_pairs_the_pose_after_tick_k_with_the_reference_of_row_k_plus_1() {
    // Computed here from the log, apart from the metrics module: the pose after tick k (time
    // (k+1) dt) against the reference sample of that time, row min(k+1, last).
    let p = problem(bundled("figure_eight"));
    let mut s = Sim::new(p.clone(), 7);
    s.enable_log().unwrap();
    let m = s.run();
    let samples = p.reference().samples();
    let last = samples.len() - 1;
    let cost = |shift: usize| {
        let log = s.log().unwrap();
        let sum: f64 = log
            .iter()
            .map(|r| {
                let q = &samples[(r.k + shift).min(last)];
                let (dx, dy) = (r.pose.x - q.x, r.pose.y - q.y);
                let dth = (r.pose.theta - q.theta + std::f64::consts::PI)
                    .rem_euclid(2.0 * std::f64::consts::PI)
                    - std::f64::consts::PI;
                dx * dx + dy * dy + dth * dth
            })
            .sum();
        sum / log.len() as f64
    };
    let (aligned, legacy) = (cost(1), cost(0));
    assert_eq!(m.ticks, s.log().unwrap().len());
    assert!(
        (m.tracking_cost - aligned).abs() <= 1e-12 * aligned,
        "{m:?} {aligned}"
    );
    assert!((m.tracking_cost_legacy - legacy).abs() <= 1e-12 * legacy);
    // The two pairings differ by far more than round-off on a moving reference.
    assert!(
        (aligned - legacy).abs() > 1e-3 * aligned,
        "{aligned} {legacy}"
    );
}

//! Model-predictive control (`controller: {type: mpc}`): bounds, fallbacks, determinism, and
//! that it tracks better than the geometric law it replaces.

mod common;

use std::sync::Arc;

use common::bundled;
use diffsim::config::{parse_yaml, ControllerKind, ProblemConfig};
use diffsim::mpc::MpcConfig;
use diffsim::sim::{Command, Sim};
use diffsim::Problem;

fn config(name: &str) -> ProblemConfig {
    parse_yaml(&std::fs::read_to_string(bundled(name)).unwrap()).unwrap()
}

fn with_mpc(mut cfg: ProblemConfig, mpc: MpcConfig) -> Arc<Problem> {
    cfg.controller.kind = ControllerKind::Mpc;
    cfg.controller.mpc = Some(mpc);
    Arc::new(Problem::new(cfg).unwrap())
}

fn mean_cost(p: &Arc<Problem>, seeds: std::ops::Range<u64>) -> (f64, usize) {
    let n = seeds.end - seeds.start;
    let (mut c, mut fallbacks) = (0.0, 0);
    for s in seeds {
        let m = Sim::new(p.clone(), s).run();
        c += m.tracking_cost;
        fallbacks += m.fallbacks;
    }
    (c / n as f64, fallbacks)
}

#[test]
fn commands_stay_within_the_wheel_limit_at_every_tick() {
    // The seed's default: the reference needs about three times the wheels' top speed, so the
    // bounds are active for most of the episode.
    let p = with_mpc(config("empty"), MpcConfig::default());
    let umax = p.config().robot.max_wheel_speed;
    let mut sim = Sim::new(p.clone(), 0);
    let mut at_limit = 0;
    while !sim.done() {
        let rec = *sim.tick(Command::Controller).unwrap();
        assert!(
            rec.cmd.r.abs() <= umax && rec.cmd.l.abs() <= umax,
            "{:?}",
            rec.cmd
        );
        at_limit += usize::from(rec.cmd.r.abs() == umax || rec.cmd.l.abs() == umax);
    }
    assert!(at_limit > 50, "the bounds bound on {at_limit} ticks only");
    assert_eq!(sim.metrics().fallbacks, 0);
}

#[test]
fn a_solver_starved_of_iterations_falls_back_and_counts_it() {
    let starved = MpcConfig {
        max_iterations: 1,
        tolerance: 1e-12,
        ..MpcConfig::default()
    };
    let p = with_mpc(config("empty"), starved);
    let m = Sim::new(p, 0).run();
    assert!(m.fallbacks > 0 && m.fallbacks <= m.ticks, "{m:?}");
    // Given its iterations, the same problem never falls back.
    let p = with_mpc(config("empty"), MpcConfig::default());
    assert_eq!(Sim::new(p, 0).run().fallbacks, 0);
}

#[test]
fn preparing_a_tick_early_changes_nothing() {
    // The environments solve MPC in `prepare` (for the residual observation); a simulation
    // that never prepares must run the same episode, bit for bit.
    let p = Arc::new(Problem::from_path(bundled("random_tracks_mpc")).unwrap());
    let (mut a, mut b) = (Sim::new(p.clone(), 7), Sim::new(p, 7));
    let mut k = 0;
    while !a.done() {
        a.prepare();
        let preview = a.controller_preview().unwrap();
        let ra = *a.tick(Command::Controller).unwrap();
        let rb = *b.tick(Command::Controller).unwrap();
        assert_eq!(ra, rb, "tick {k}");
        assert_eq!(preview, ra.cmd, "tick {k}");
        // A tick driven by other wheel commands after a prepared solve changes nothing either.
        if k % 50 == 25 && !a.done() {
            a.prepare();
            let w = Command::Wheels(diffsim::math::Wheels::new(3.0, -3.0));
            assert_eq!(*a.tick(w).unwrap(), *b.tick(w).unwrap(), "tick {k}");
        }
        k += 1;
    }
    assert_eq!(a.metrics(), b.metrics());
}

#[test]
fn the_bundled_mpc_beats_the_given_gains_on_held_out_tasks() {
    let mpc = Arc::new(Problem::from_path(bundled("random_tracks_mpc")).unwrap());
    let given = Arc::new(Problem::from_path(bundled("random_tracks")).unwrap());
    let seeds = 9_000_000_000..9_000_000_040;
    let (c_mpc, fallbacks) = mean_cost(&mpc, seeds.clone());
    let (c_given, _) = mean_cost(&given, seeds);
    assert!(
        c_mpc < 0.5 * c_given,
        "MPC {c_mpc} vs given gains {c_given}"
    );
    assert_eq!(fallbacks, 0);
}

#[test]
fn the_model_keeps_the_nominal_motor_lag_of_a_randomized_problem() {
    let p = Arc::new(Problem::from_path(bundled("random_tracks_mpc")).unwrap());
    let nominal = p.config().robot.time_constant;
    for seed in 0..20 {
        let ep = p.episode(seed);
        let m = ep.config().controller.mpc().unwrap();
        assert_eq!(m.time_constant, Some(nominal), "seed {seed}");
        assert_ne!(ep.config().robot.time_constant, nominal);
    }
}

#[test]
fn bad_mpc_settings_name_their_field() {
    for (mpc, field) in [
        (
            MpcConfig {
                horizon: 0,
                ..MpcConfig::default()
            },
            "controller.mpc.horizon",
        ),
        (
            MpcConfig {
                effort: 0.0,
                rate: 0.0,
                ..MpcConfig::default()
            },
            "controller.mpc.effort",
        ),
        (
            MpcConfig {
                heading: f64::NAN,
                ..MpcConfig::default()
            },
            "controller.mpc.heading",
        ),
        (
            MpcConfig {
                time_constant: Some(-1.0),
                ..MpcConfig::default()
            },
            "controller.mpc.time_constant",
        ),
    ] {
        let mut cfg = config("feasible");
        cfg.controller.kind = ControllerKind::Mpc;
        cfg.controller.mpc = Some(mpc);
        let e = Problem::new(cfg).unwrap_err();
        assert_eq!(e.field, field, "{e}");
    }
    // MPC settings under the geometric law are refused.
    let mut cfg = config("feasible");
    cfg.controller.mpc = Some(MpcConfig::default());
    assert_eq!(Problem::new(cfg).unwrap_err().field, "controller.mpc");
}

/// MPC predicts with the robot's own functions over dual numbers since the hand-written model
/// went: its commands match those of the hand-written model (recorded in
/// `tests/data/mpc_commands.txt` before the change, with the same pattern of early solves and
/// residual commands) to round-off on 100 episodes.
#[test]
fn commands_match_the_hand_written_model_to_round_off() {
    use diffsim::Wheels;
    // The plain law's recording: the file random_tracks_mpc was when it was made.
    let p = Arc::new(Problem::from_path(common::data("random_tracks_mpc_plain.yaml")).unwrap());
    let text = std::fs::read_to_string(common::data("mpc_commands.txt")).unwrap();
    let close = |a: f64, b: f64, what: &str| {
        assert!(
            (a - b).abs() <= 1e-9 * a.abs().max(1.0),
            "{what}: {a} now, {b} recorded"
        );
    };
    let mut episodes = 0;
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        let f: Vec<f64> = line.split(' ').map(|v| v.parse().unwrap()).collect();
        let seed = f[0] as u64;
        let mut sim = Sim::new(p.clone(), seed);
        let (mut k, mut sr, mut sl, mut sq) = (0usize, 0.0, 0.0, 0.0);
        let mut samples = vec![];
        while !sim.done() {
            let cmd = match k % 7 {
                3 => {
                    sim.prepare();
                    Command::Controller
                }
                5 => Command::Residual(Wheels::new(0.5, -0.25)),
                _ => Command::Controller,
            };
            let c = sim.tick(cmd).unwrap().cmd;
            (sr, sl, sq) = (sr + c.r, sl + c.l, sq + c.r * c.r + c.l * c.l);
            if k % 25 == 0 {
                samples.extend([k as f64, c.r, c.l]);
            }
            k += 1;
        }
        assert_eq!(k, f[1] as usize, "seed {seed}: ticks");
        assert_eq!(sim.metrics().fallbacks, f[2] as usize, "seed {seed}");
        for (i, (now, then)) in [sr, sl, sq].iter().zip(&f[3..6]).enumerate() {
            close(*now, *then, &format!("seed {seed}: sum {i}"));
        }
        assert_eq!(samples.len(), f.len() - 6, "seed {seed}");
        for (i, (now, then)) in samples.iter().zip(&f[6..]).enumerate() {
            close(*now, *then, &format!("seed {seed}: sample {i}"));
        }
        episodes += 1;
    }
    assert_eq!(episodes, 100);
}

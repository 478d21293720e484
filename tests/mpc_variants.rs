//! MPC's variants (`controller.mpc`: `inner`, `resolve_every`, `along`, `terminal`, `block`):
//! each one's commands against a reference computed here, seeded episodes bit for bit, early
//! solves that change nothing, the knobs they add, and settings refused by name.

mod common;

use std::sync::Arc;

use common::bundled;
use diffsim::config::{parse_yaml, ControllerKind, ProblemConfig};
use diffsim::mpc::{Inner, Mpc, MpcConfig, MpcState, Terminal};
use diffsim::sim::{Command, Sim};
use diffsim::{Problem, Wheels};
use nalgebra::{SMatrix, SVector};

fn config(name: &str) -> ProblemConfig {
    parse_yaml(&std::fs::read_to_string(bundled(name)).unwrap()).unwrap()
}

/// The plain MPC law of `random_tracks` (as `random_tracks_mpc` was before its best variant
/// replaced it): the variants are each measured against it.
fn plain() -> ProblemConfig {
    parse_yaml(&std::fs::read_to_string(common::data("random_tracks_mpc_plain.yaml")).unwrap())
        .unwrap()
}

fn with_mpc(mut cfg: ProblemConfig, mpc: MpcConfig) -> Arc<Problem> {
    cfg.controller.kind = ControllerKind::Mpc;
    cfg.controller.mpc = Some(mpc);
    Arc::new(Problem::new(cfg).unwrap())
}

/// The plain `random_tracks` MPC with its MPC section changed by `f`.
fn tracks(f: impl FnOnce(&mut MpcConfig)) -> Arc<Problem> {
    let cfg = plain();
    let mut m = cfg.controller.mpc.unwrap();
    f(&mut m);
    with_mpc(cfg, m)
}

/// Every variant, each alone and the cascade with a re-solve every 2 ticks.
fn variants() -> Vec<(&'static str, MpcConfig)> {
    let base = plain().controller.mpc.unwrap();
    vec![
        (
            "inner: pi",
            MpcConfig {
                inner: Inner::Pi,
                ..base
            },
        ),
        (
            "resolve_every: 3",
            MpcConfig {
                resolve_every: 3,
                ..base
            },
        ),
        (
            "inner: pi, resolve_every: 2",
            MpcConfig {
                inner: Inner::Pi,
                resolve_every: 2,
                ..base
            },
        ),
        (
            "along: 1",
            MpcConfig {
                along: Some(1.0),
                ..base
            },
        ),
        (
            "terminal: riccati",
            MpcConfig {
                terminal: Terminal::Riccati,
                ..base
            },
        ),
        (
            "block: 5, horizon: 100",
            MpcConfig {
                block: 5,
                horizon: 100,
                ..base
            },
        ),
    ]
}

#[test]
fn a_cascaded_tick_is_the_wheel_pi_law_on_the_plain_mpc_command() {
    // The plain law's solve, run here on its own state, gives u*; the wheel loops are written
    // out here: e = u* - u_hat, I += e dt, u = u* + kp e + ki I, clipped.
    let mut cfg = config("feasible");
    cfg.controller.gains.kp_r = 0.4;
    cfg.controller.gains.kp_l = 0.3;
    cfg.controller.gains.ki_r = 0.2;
    cfg.controller.gains.ki_l = 0.1;
    let plain = MpcConfig::default();
    let p = with_mpc(
        cfg.clone(),
        MpcConfig {
            inner: Inner::Pi,
            ..plain
        },
    );
    let g = cfg.controller.gains;
    let (dt, umax) = (cfg.time_step, cfg.robot.max_wheel_speed);
    let mpc = Mpc::from_config(p.config(), &plain);
    let mut st = MpcState::default();
    let (mut ir, mut il) = (0.0, 0.0);
    let mut sim = Sim::new(p.clone(), 3);
    let mut clipped = 0;
    for k in 0..120 {
        sim.prepare();
        let seen = *sim.seen();
        let u_star = mpc
            .solve(&mut st, p.reference(), k, &seen.estimate, seen.u_hat)
            .unwrap();
        mpc.applied(&mut st, u_star, true);
        let (er, el) = (u_star.r - seen.u_hat.r, u_star.l - seen.u_hat.l);
        ir += er * dt;
        il += el * dt;
        let want = Wheels::new(
            (u_star.r + g.kp_r * er + g.ki_r * ir).clamp(-umax, umax),
            (u_star.l + g.kp_l * el + g.ki_l * il).clamp(-umax, umax),
        );
        clipped += usize::from(want.r.abs() == umax || want.l.abs() == umax);
        let rec = *sim.tick(Command::Controller).unwrap();
        assert_eq!(rec.cmd, want, "tick {k}");
        assert_eq!((rec.pi.ir, rec.pi.il), (ir, il), "tick {k}");
    }
    assert!(
        clipped < 120,
        "every tick at the limit: the loops were not seen"
    );
    // With no PI gain the cascade is the plain law, bit for bit.
    let mut cfg0 = cfg.clone();
    [
        cfg0.controller.gains.kp_r,
        cfg0.controller.gains.kp_l,
        cfg0.controller.gains.ki_r,
        cfg0.controller.gains.ki_l,
    ] = [0.0; 4];
    let cascade = with_mpc(
        cfg0.clone(),
        MpcConfig {
            inner: Inner::Pi,
            ..plain
        },
    );
    let plain = with_mpc(cfg0, plain);
    assert_eq!(Sim::new(cascade, 5).run(), Sim::new(plain, 5).run());
}

#[test]
fn the_path_frame_with_along_equal_to_position_is_the_isotropic_cost() {
    let plain = tracks(|_| {});
    let q = plain.config().controller.mpc.unwrap().position;
    let same = tracks(|m| m.along = Some(q));
    let other = tracks(|m| m.along = Some(0.1 * q));
    for seed in [0, 1, 2] {
        let (mut a, mut b, mut c) = (
            Sim::new(plain.clone(), seed),
            Sim::new(same.clone(), seed),
            Sim::new(other.clone(), seed),
        );
        let mut differs = 0;
        for k in 0..200 {
            let ca = a.tick(Command::Controller).unwrap().cmd;
            let cb = b.tick(Command::Controller).unwrap().cmd;
            let cc = c.tick(Command::Controller).unwrap().cmd;
            for (x, y) in [(ca.r, cb.r), (ca.l, cb.l)] {
                assert!(
                    (x - y).abs() <= 1e-9 * x.abs().max(1.0),
                    "seed {seed} tick {k}"
                );
            }
            differs += usize::from((ca.r - cc.r).abs() > 1e-6);
        }
        assert!(
            differs > 100,
            "seed {seed}: along = 0.1 position changed {differs} ticks"
        );
    }
}

#[test]
fn the_riccati_terminal_solves_the_discrete_riccati_equation() {
    type M7 = SMatrix<f64, 7, 7>;
    type M72 = SMatrix<f64, 7, 2>;
    for along in [None, Some(0.5)] {
        let p = tracks(|m| {
            m.terminal = Terminal::Riccati;
            m.along = along;
        });
        let ep = p.episode(4);
        let m = *ep.mpc().unwrap().config();
        let umax = ep.config().robot.max_wheel_speed;
        let (qd, qu) = (m.rate / (umax * umax), m.effort / (umax * umax));
        let mut checked = 0;
        for k in [40, 120, 200] {
            let r = ep.reference();
            let end = r.at_tick(k + m.horizon);
            if end.v < 0.05 {
                continue; // at rest the lateral error is not stabilizable: no solution
            }
            let (a, b, pm) = ep.mpc().unwrap().terminal_at(r, k, 20_000).unwrap();
            // The stage cost, written out here: the position weight in the reference's frame
            // at the horizon's end, the heading's, and the rate term on the previous command.
            let mut q = M7::zeros();
            let (c, s) = (end.theta.cos(), end.theta.sin());
            let qa = along.unwrap_or(m.position);
            let t = SVector::<f64, 2>::new(c, s);
            let w = SMatrix::<f64, 2, 2>::identity() * m.position
                + t * t.transpose() * (qa - m.position);
            q.fixed_view_mut::<2, 2>(0, 0).copy_from(&w);
            q[(2, 2)] = m.heading;
            q[(5, 5)] = qd;
            q[(6, 6)] = qd;
            let rr = SMatrix::<f64, 2, 2>::identity() * (qu + qd);
            let mut n = M72::zeros();
            n[(5, 0)] = -qd;
            n[(6, 1)] = -qd;
            let g = a.transpose() * pm * b + n;
            let rhs = q + a.transpose() * pm * a
                - g * (rr + b.transpose() * pm * b).try_inverse().unwrap() * g.transpose();
            let res = (pm - rhs).amax() / pm.amax();
            assert!(res < 1e-9, "along {along:?}, tick {k}: residual {res}");
            // Positive definite on the pose (the cost-to-go of any pose error is positive).
            assert!(pm.fixed_view::<3, 3>(0, 0).cholesky().is_some());
            checked += 1;
        }
        assert!(checked >= 2, "{checked}");
    }
    // In an episode the terminal cost changes the commands, converges and never falls back.
    let plain = Sim::new(tracks(|_| {}), 4).run();
    let riccati = Sim::new(tracks(|m| m.terminal = Terminal::Riccati), 4).run();
    assert_ne!(plain.tracking_cost, riccati.tracking_cost);
    assert_eq!(riccati.fallbacks, 0);
}

#[test]
fn resolving_every_m_ticks_solves_ceil_t_over_m_times_and_follows_the_plan_between() {
    for m in [1, 2, 3, 7, 20] {
        let p = tracks(|c| c.resolve_every = m);
        let mut sim = Sim::new(p.clone(), 11);
        let mut plan: Vec<[f64; 2]> = vec![];
        let (mut k, mut solve_tick) = (0, 0);
        while !sim.done() {
            let before = sim.law_state().mpc_solves();
            let cmd = sim.tick(Command::Controller).unwrap().cmd;
            let solved = sim.law_state().mpc_solves() > before;
            assert_eq!(solved, k % m == 0, "M {m}, tick {k}");
            if solved {
                plan = sim.law_state().mpc_plan().to_vec();
                solve_tick = k;
            }
            // The tick's command is the kept plan's of its tick, clipped.
            let c = plan[k - solve_tick];
            let umax = p.config().robot.max_wheel_speed;
            assert_eq!(
                cmd,
                Wheels::new(c[0].clamp(-umax, umax), c[1].clamp(-umax, umax)),
                "M {m}, tick {k}"
            );
            k += 1;
        }
        assert_eq!(sim.law_state().mpc_solves(), k.div_ceil(m), "M {m}");
        assert_eq!(sim.metrics().fallbacks, 0);
    }
}

#[test]
fn move_blocking_holds_the_command_deviation_within_blocks() {
    // The nominal commands, written out here: the reference's wheel speeds through the inverse
    // of the model's lag, c* = (w_{j+1} - alpha w_j) / (1 - alpha).
    let (b, n) = (4, 40);
    let p = tracks(|c| {
        c.block = b;
        c.horizon = n;
    });
    let mut sim = Sim::new(p.clone(), 2);
    let ep = sim.problem().clone();
    let cfg = ep.config();
    let (r, l) = (cfg.estimator.wheel_radius, cfg.estimator.base_diameter);
    let tau = cfg.controller.mpc.unwrap().time_constant.unwrap();
    let alpha = (-cfg.time_step / tau).exp();
    let wheels = |k: usize| {
        let q = ep.reference().at_tick(k);
        [(q.v + q.omega * l / 2.0) / r, (q.v - q.omega * l / 2.0) / r]
    };
    let mut checked = 0;
    for k in 0..150 {
        sim.tick(Command::Controller).unwrap();
        let plan = sim.law_state().mpc_plan();
        assert_eq!(plan.len(), n);
        assert_eq!(sim.prediction().len(), n / b);
        let dev: Vec<[f64; 2]> = (0..n)
            .map(|j| {
                let (w0, w1) = (wheels(k + j), wheels(k + j + 1));
                [0, 1].map(|i| plan[j][i] - (w1[i] - alpha * w0[i]) / (1.0 - alpha))
            })
            .collect();
        let mut moves = 0;
        for j in 1..n {
            let step = (dev[j][0] - dev[j - 1][0]).abs() + (dev[j][1] - dev[j - 1][1]).abs();
            if j % b == 0 {
                moves += usize::from(step > 1e-9);
            } else {
                assert!(step < 1e-6, "tick {k}, plan tick {j}: {step}");
            }
        }
        checked += usize::from(moves > 0);
    }
    assert!(
        checked > 100,
        "the plan's blocks moved on {checked} ticks only"
    );
    // Every tick of a block within the bounds where they can be held (the tracks' nominal
    // commands stay well within them), and each tick's command clipped.
    for c in sim.law_state().mpc_plan() {
        let umax = p.config().robot.max_wheel_speed;
        assert!(c[0].abs() <= umax * (1.0 + 1e-12) && c[1].abs() <= umax * (1.0 + 1e-12));
    }
    // Where the reference needs about three times the wheels' speed (its nominal swings by
    // more than the range within a block), the commands are still clipped; a solve that the
    // relaxed bounds keep from converging in its iterations falls back, counted.
    let umax = p.config().robot.max_wheel_speed;
    let mut sim = Sim::new(
        with_mpc(
            config("empty"),
            MpcConfig {
                block: 5,
                horizon: 60,
                ..MpcConfig::default()
            },
        ),
        0,
    );
    while !sim.done() {
        let c = sim.tick(Command::Controller).unwrap().cmd;
        assert!(c.r.abs() <= umax && c.l.abs() <= umax);
    }
    let m = sim.metrics();
    assert!(m.fallbacks < m.ticks / 20, "{m:?}");
}

#[test]
fn every_variant_runs_seeded_episodes_bit_for_bit_and_early_solves_change_nothing() {
    for (name, m) in variants() {
        let cfg = plain();
        let p = with_mpc(cfg, m);
        for seed in [7, 8] {
            assert_eq!(
                Sim::new(p.clone(), seed).run(),
                Sim::new(p.clone(), seed).run(),
                "{name}"
            );
            // Prepared ticks, other callers' wheel commands and residuals, against plain ticks.
            let (mut a, mut b) = (Sim::new(p.clone(), seed), Sim::new(p.clone(), seed));
            let mut k = 0;
            while !a.done() {
                let cmd = match k % 11 {
                    4 => Command::Wheels(Wheels::new(3.0, -3.0)),
                    7 => Command::Residual(Wheels::new(0.5, -0.25)),
                    _ => Command::Controller,
                };
                a.prepare();
                if cmd == Command::Controller {
                    let preview = a.controller_preview().unwrap();
                    let ra = *a.tick(cmd).unwrap();
                    assert_eq!(preview, ra.cmd, "{name}, tick {k}");
                    assert_eq!(ra, *b.tick(cmd).unwrap(), "{name}, tick {k}");
                } else {
                    assert_eq!(
                        *a.tick(cmd).unwrap(),
                        *b.tick(cmd).unwrap(),
                        "{name}, tick {k}"
                    );
                }
                k += 1;
            }
            assert_eq!(a.metrics(), b.metrics(), "{name}");
            assert_eq!(a.metrics().fallbacks, 0, "{name}");
        }
    }
}

#[test]
fn the_defaults_written_out_are_todays_mpc() {
    let text = std::fs::read_to_string(common::data("random_tracks_mpc_plain.yaml")).unwrap();
    let written = text.replace(
        "    horizon: 20\n",
        "    horizon: 20\n    inner: none\n    resolve_every: 1\n    terminal: none\n    block: 1\n",
    );
    assert_ne!(text, written);
    let (a, b) = (
        Arc::new(Problem::from_yaml_str(&text).unwrap()),
        Arc::new(Problem::from_yaml_str(&written).unwrap()),
    );
    assert_eq!(a.config(), b.config());
    // The defaults are not written back (files of before stay byte for byte the same).
    let yaml = b.config().to_yaml();
    for field in ["inner", "resolve_every", "terminal", "block", "along"] {
        assert!(!yaml.contains(field), "{yaml}");
    }
}

#[test]
fn the_variants_knobs_are_their_weights_and_the_cascades_pi_gains() {
    let p = tracks(|m| {
        m.along = Some(2.0);
        m.inner = Inner::Pi;
    });
    let k = p.law().knobs(p.config());
    assert_eq!(k.key, "mpc_weights");
    assert_eq!(
        k.names,
        ["position", "along", "heading", "effort", "rate", "kp_r", "kp_l", "ki_r", "ki_l"]
    );
    let g = p.config().controller.gains;
    let m = p.config().controller.mpc.unwrap();
    assert_eq!(
        k.values,
        [m.position, 2.0, m.heading, m.effort, m.rate, g.kp_r, g.kp_l, g.ki_r, g.ki_l]
    );
    let v = [3.0, 0.5, 2.0, 0.1, 0.01, 0.2, 0.3, 0.04, 0.05];
    let q = p.with_knobs(&v, "knobs").unwrap();
    assert_eq!(q.law().knobs(q.config()).values, v);
    let qm = q.config().controller.mpc.unwrap();
    assert_eq!((qm.position, qm.along, qm.heading), (3.0, Some(0.5), 2.0));
    let qg = q.config().controller.gains;
    assert_eq!((qg.kx, qg.kp_r, qg.ki_l), (g.kx, 0.2, 0.05));
    for (i, field) in [(1, "knobs.along"), (5, "knobs.kp_r"), (8, "knobs.ki_l")] {
        let mut bad = v;
        bad[i] = -1.0;
        assert_eq!(p.with_knobs(&bad, "knobs").unwrap_err().field, field);
    }
    let e = p.with_knobs(&v[..4], "knobs").unwrap_err();
    assert_eq!(e.field, "knobs");
    assert!(
        e.to_string()
            .contains("needs 9 values (position, along, heading"),
        "{e}"
    );
    // Each variant alone: its own names; the plain law's four otherwise.
    let names = |f: fn(&mut MpcConfig)| {
        let p = tracks(f);
        p.law().knobs(p.config()).names
    };
    assert_eq!(names(|_| {}), ["position", "heading", "effort", "rate"]);
    assert_eq!(
        names(|m| m.terminal = Terminal::Riccati),
        ["position", "heading", "effort", "rate"]
    );
    assert_eq!(names(|m| m.inner = Inner::Pi).len(), 8);
}

#[test]
fn bad_variant_settings_name_their_field() {
    let base = MpcConfig::default();
    for (mpc, field, says) in [
        (
            MpcConfig {
                resolve_every: 0,
                ..base
            },
            "controller.mpc.resolve_every",
            "[1, horizon = 20]",
        ),
        (
            MpcConfig {
                resolve_every: 21,
                ..base
            },
            "controller.mpc.resolve_every",
            "got 21",
        ),
        (
            MpcConfig { block: 0, ..base },
            "controller.mpc.block",
            "divide the horizon",
        ),
        (
            MpcConfig { block: 3, ..base },
            "controller.mpc.block",
            "got 3",
        ),
        (
            MpcConfig {
                along: Some(f64::NAN),
                ..base
            },
            "controller.mpc.along",
            "",
        ),
        (
            MpcConfig {
                along: Some(-1.0),
                ..base
            },
            "controller.mpc.along",
            "",
        ),
        (
            MpcConfig {
                position: 0.0,
                heading: 0.0,
                along: Some(0.0),
                ..base
            },
            "controller.mpc.position",
            "nothing to track",
        ),
    ] {
        let mut cfg = config("feasible");
        cfg.controller.kind = ControllerKind::Mpc;
        cfg.controller.mpc = Some(mpc);
        let e = Problem::new(cfg).unwrap_err();
        assert_eq!(e.field, field, "{e}");
        assert!(e.to_string().contains(says), "{e}");
    }
    // Along-track weight alone is something to track.
    let mut cfg = config("feasible");
    cfg.controller.kind = ControllerKind::Mpc;
    cfg.controller.mpc = Some(MpcConfig {
        position: 0.0,
        heading: 0.0,
        along: Some(1.0),
        ..base
    });
    Problem::new(cfg).unwrap();
    // An unknown variant is refused by the schema, naming the section.
    let text = std::fs::read_to_string(common::data("random_tracks_mpc_plain.yaml"))
        .unwrap()
        .replace("    horizon: 20\n", "    horizon: 20\n    inner: pid\n");
    let e = Problem::from_yaml_str(&text).unwrap_err();
    assert!(
        e.to_string().contains("controller.mpc") && e.to_string().contains("pid"),
        "{e}"
    );
}

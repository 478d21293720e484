//! Golden parity: the noise-free cases of the established NumPy implementation, compared
//! column by column at every tick.

mod common;

use common::{data, problem, read_csv};
use diffsim::{simulate, SIGNALS};

const TOL: f64 = 1e-6;

fn check_case(case: &str) {
    let p = problem(data(&format!("{case}.yaml")));
    let golden = read_csv(data(&format!("{case}.csv")));
    let (log, _) = simulate(p.clone(), 0).unwrap();
    let n = golden["k"].len();
    assert_eq!(log.len(), n, "{case}: tick count");
    let mut compared = 0;
    let mut worst = (0.0f64, "");
    for (col, name) in SIGNALS.iter().enumerate() {
        let Some(expect) = golden.get(*name) else {
            continue;
        };
        compared += 1;
        for (k, rec) in log.iter().enumerate() {
            let got = rec.values()[col];
            let want = expect[k];
            if want.is_nan() {
                assert!(got.is_nan(), "{case}: {name}[{k}] = {got}, golden NaN");
                continue;
            }
            let d = (got - want).abs();
            if d > worst.0 {
                worst = (d, name);
            }
            assert!(
                d <= TOL,
                "{case}: {name}[{k}] = {got}, golden {want} (diff {d:e})"
            );
        }
    }
    // Every golden column but t_grid is one of ours.
    let expected_cols = golden.len() - usize::from(golden.contains_key("t_grid"));
    assert_eq!(compared, expected_cols, "{case}: columns compared");
    eprintln!(
        "{case}: {compared} columns x {n} ticks, worst diff {:e} in {}",
        worst.0, worst.1
    );

    // The planner's samples against the reference file.
    let rref = read_csv(data(&format!("{case}_reference.csv")));
    let samples = p.reference().samples();
    assert_eq!(samples.len(), rref["x"].len());
    for (i, s) in samples.iter().enumerate() {
        for (name, got) in [
            ("x", s.x),
            ("y", s.y),
            ("theta", s.theta),
            ("vx", s.vx),
            ("vy", s.vy),
            ("omega", s.omega),
            ("ax", s.ax),
            ("ay", s.ay),
        ] {
            let want = rref[name][i];
            assert!(
                (got - want).abs() <= TOL,
                "{case} reference {name}[{i}]: {got} vs {want}"
            );
        }
    }
}

#[test]
fn empty_ideal_matches_golden() {
    check_case("empty_ideal");
}

#[test]
fn lag_saturation_matches_golden() {
    check_case("lag_saturation");
}

#[test]
fn dead_reckoning_matches_golden() {
    check_case("dead_reckoning");
}

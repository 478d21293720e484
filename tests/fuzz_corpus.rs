//! The fuzz target's property (`diffsim::fuzzing::yaml_and_ticks`) over a generated corpus, on
//! stable: every bundled problem and test problem mutated many ways (numbers replaced by
//! extremes, lines dropped or repeated, brackets and tags inserted, bytes flipped). Each case
//! is refused with a named error or runs finite; none panics. `cargo +nightly fuzz run
//! yaml_tick` (see `fuzz/`) explores the same property without end.
//!
//! No case is timed: the work of each is bounded by construction (the harness's ticks, the
//! limits on a problem's samples and ticks, [`diffsim::randomize::MAX_TRACK_TRIES`] draws of a
//! randomized task), whatever the machine's speed. The slowest cases are long tracks (a
//! mutated arena 10 km wide: references of about 1.5 million samples, each drawn and checked
//! a few times per reset); they take seconds in this build, which is their honest cost.

use diffsim::fuzzing::{yaml_and_ticks, FuzzOutcome};
use rand::{Rng, RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Cases generated (about 10 s in a debug build on one core).
const CASES: usize = 10_000;

const EXTREMES: [&str; 24] = [
    "1e308", "-1e308", "1e-300", "0", "-0.0", "1e154", "1e200", "1e-100", ".nan", ".inf", "-.inf",
    "1e4", "-1e4", "10001", "1e-4", "0.99999", "1", "-1", "2", "1e6", "3.5", "100", "true", "~",
];

fn sources() -> Vec<String> {
    let root = env!("CARGO_MANIFEST_DIR");
    let mut out = vec![];
    for dir in ["diffsim_env/problems", "tests/data"] {
        let mut paths: Vec<_> = std::fs::read_dir(format!("{root}/{dir}"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
            .collect();
        paths.sort();
        out.extend(paths.iter().map(|p| std::fs::read_to_string(p).unwrap()));
    }
    out
}

/// Byte ranges of the numbers in `text`.
fn numbers(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut out = vec![];
    let mut i = 0;
    while i < b.len() {
        let starts = (b[i].is_ascii_digit() || b[i] == b'-')
            && (i == 0 || matches!(b[i - 1], b' ' | b'[' | b','));
        if starts {
            let j = i
                + 1
                + b[i + 1..]
                    .iter()
                    .take_while(|c| c.is_ascii_digit() || matches!(c, b'.' | b'e' | b'-' | b'+'))
                    .count();
            out.push((i, j));
            i = j;
        } else {
            i += 1;
        }
    }
    out
}

fn mutate(src: &str, rng: &mut impl Rng) -> Vec<u8> {
    let mut text = src.to_string();
    for _ in 0..rng.random_range(1..4) {
        match rng.random_range(0..10) {
            0..=4 => {
                let nums = numbers(&text);
                if nums.is_empty() {
                    continue;
                }
                let (a, b) = nums[rng.random_range(0..nums.len())];
                let v = if rng.random_bool(0.7) {
                    EXTREMES[rng.random_range(0..EXTREMES.len())].to_string()
                } else {
                    let e: i32 = rng.random_range(-12..12);
                    format!("{}e{e}", rng.random_range(-9.0..9.0))
                };
                text.replace_range(a..b, &v);
            }
            5 => {
                let lines: Vec<&str> = text.lines().collect();
                let drop = rng.random_range(0..lines.len());
                text = lines
                    .iter()
                    .enumerate()
                    .filter(|(i, _)| *i != drop)
                    .map(|(_, l)| format!("{l}\n"))
                    .collect();
            }
            6 => {
                let lines: Vec<&str> = text.lines().collect();
                let l = lines[rng.random_range(0..lines.len())];
                text.push_str(&format!("{l}\n"));
            }
            7 => {
                let depth = rng.random_range(1..60);
                text.push_str(&format!(
                    "extra: {}1{}\n",
                    "[".repeat(depth),
                    "]".repeat(depth)
                ));
            }
            8 => {
                let at = rng.random_range(0..text.len());
                if text.is_char_boundary(at) {
                    text.insert_str(
                        at,
                        ["!tag ", "&a ", "*a", "{", "]", "- ", ": "][rng.random_range(0..7)],
                    );
                }
            }
            _ => {}
        }
    }
    let mut bytes = text.into_bytes();
    if rng.random_bool(0.05) {
        let i = rng.random_range(0..bytes.len());
        bytes[i] = rng.random();
    }
    bytes
}

#[test]
fn generated_corpus_is_refused_by_name_or_runs_finite() {
    let sources = sources();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(12);
    let (mut ran, mut refused, mut other) = (0, 0, 0);
    for case in 0..CASES {
        let src = &sources[case % sources.len()];
        let input = mutate(src, &mut rng);
        match yaml_and_ticks(&input) {
            FuzzOutcome::Ran => ran += 1,
            FuzzOutcome::Refused => refused += 1,
            FuzzOutcome::NotText => other += 1,
        }
    }
    println!("{CASES} cases: {ran} ran, {refused} refused, {other} not text");
    // The corpus must exercise both sides of the property.
    assert!(
        ran > CASES / 10 && refused > CASES / 4,
        "ran {ran}, refused {refused}"
    );
}

#[test]
fn every_bundled_problem_runs_finite() {
    for src in sources() {
        assert_eq!(yaml_and_ticks(src.as_bytes()), FuzzOutcome::Ran, "{src}");
    }
}

/// A value of `range` at one of its ends or log-uniform inside it.
fn corner(rng: &mut impl Rng, (lo, hi): (f64, f64)) -> f64 {
    match rng.random_range(0..4) {
        0 => lo,
        1 => hi,
        _ if lo > 0.0 => (lo.ln() + (hi.ln() - lo.ln()) * rng.random::<f64>()).exp(),
        _ => lo + (hi - lo) * rng.random::<f64>(),
    }
}

/// Every number of the problem at once at (or near) the ends of its physical range, whole
/// episodes: all outputs finite. This is the promise of the ranges in `src/limits.rs`.
#[test]
fn problems_at_the_corners_of_every_range_run_finite() {
    use diffsim::config::{parse_yaml, EstimatorKind, Waypoint};
    use diffsim::limits::*;
    use std::sync::Arc;

    let base = parse_yaml(include_str!("../diffsim_env/problems/empty.yaml")).unwrap();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
    let (mut ran, mut refused) = (0, 0);
    for case in 0..400 {
        let mut c = base.clone();
        let coord = |rng: &mut Xoshiro256PlusPlus| corner(rng, (-MAX_COORDINATE, MAX_COORDINATE));
        let heading = |rng: &mut Xoshiro256PlusPlus| corner(rng, (-MAX_HEADING, MAX_HEADING));
        c.time_step = corner(&mut rng, TIME_STEP);
        c.sim_time = c.time_step * rng.random_range(1..3000) as f64;
        c.planner.time = c.time_step * rng.random_range(1..3000) as f64;
        c.environment.min.x = -MAX_COORDINATE;
        c.environment.min.y = -MAX_COORDINATE;
        c.environment.max.x = MAX_COORDINATE;
        c.environment.max.y = MAX_COORDINATE;
        c.start = Waypoint::with_heading(coord(&mut rng), coord(&mut rng), heading(&mut rng));
        c.goal = Waypoint::with_heading(coord(&mut rng), coord(&mut rng), heading(&mut rng));
        c.planner.waypoints = (0..rng.random_range(0..4))
            .map(|_| Waypoint::new(coord(&mut rng), coord(&mut rng)))
            .collect();
        let g: [f64; 7] = std::array::from_fn(|_| corner(&mut rng, (0.0, MAX_GAIN)));
        c.controller.gains = diffsim::Gains::from_array(g);
        c.robot.wheel_radius = corner(&mut rng, WHEEL_RADIUS);
        c.robot.base_diameter = corner(&mut rng, BASE_DIAMETER);
        c.robot.max_wheel_speed = corner(&mut rng, MAX_WHEEL_SPEED);
        c.robot.time_constant = corner(&mut rng, (0.0, MAX_TIME_CONSTANT));
        c.robot.slip_r = corner(&mut rng, (0.0, 0.999));
        c.robot.slip_l = corner(&mut rng, (0.0, 0.999));
        let e = &mut c.estimator;
        e.kind = if case % 2 == 0 {
            EstimatorKind::Kf
        } else {
            EstimatorKind::Dr
        };
        e.wheel_radius = corner(&mut rng, WHEEL_RADIUS);
        e.base_diameter = corner(&mut rng, BASE_DIAMETER);
        e.noise_pos = corner(&mut rng, (0.0, MAX_NOISE));
        e.noise_angle = corner(&mut rng, (0.0, MAX_NOISE));
        e.enc_angle_noise = corner(&mut rng, (0.0, MAX_NOISE));
        e.proc_pos_std = corner(&mut rng, (0.0, MAX_NOISE));
        e.proc_theta_std = corner(&mut rng, (0.0, MAX_NOISE));
        e.start = Some(Waypoint::with_heading(
            coord(&mut rng),
            coord(&mut rng),
            heading(&mut rng),
        ));
        let problem = match diffsim::Problem::new(c.clone()) {
            Ok(p) => Arc::new(p),
            Err(e) => {
                // Only the plan may refuse (a cusp); every number is in its range.
                assert_eq!(e.field, "planner", "case {case}: {e}");
                refused += 1;
                continue;
            }
        };
        let yaml = c.to_yaml();
        assert_eq!(yaml_and_ticks(yaml.as_bytes()), FuzzOutcome::Ran, "{yaml}");
        let m = diffsim::Sim::new(problem, case).run();
        assert!(
            m.values().iter().all(|v| v.is_finite()),
            "case {case}: {m:?}\n{yaml}"
        );
        ran += 1;
    }
    println!("corners: {ran} ran whole episodes, {refused} plans refused as cusps");
    assert!(ran > 200, "{ran}");
}

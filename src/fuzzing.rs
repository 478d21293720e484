//! The body of the fuzz targets in `fuzz/` (`cargo +nightly fuzz run yaml_tick`), kept in the
//! crate so that the stable test suite runs the very same checks over a generated corpus
//! (`tests/fuzz_corpus.rs`).
//!
//! The property: any bytes either fail to load with a [`crate::ConfigError`] that names a
//! field, or load into a problem whose ticks are all finite; nothing panics, nothing hangs.

use std::sync::Arc;

use crate::problem::Problem;
use crate::rl::env::{ActionKind, Env, EnvSpec};
use crate::sim::check_episode;
use crate::sim::{Command, Sim, SIGNALS};
use crate::Wheels;

/// Ticks run on an accepted problem (the costly part of a case).
pub const FUZZ_TICKS: usize = 64;

/// What one input did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FuzzOutcome {
    /// Not UTF-8 text.
    NotText,
    /// Refused with an error naming a field.
    Refused,
    /// Loaded, and every tick run was finite.
    Ran,
}

/// Signals that are NaN by definition with dead reckoning (no covariance).
fn nan_by_definition(name: &str) -> bool {
    name == "detS" || (name.len() == 3 && name.starts_with('P'))
}

/// Parse `data` as a problem; if it loads, run [`FUZZ_TICKS`] ticks with the controller, with
/// wheel commands and through an environment, and panic on any non-finite output.
pub fn yaml_and_ticks(data: &[u8]) -> FuzzOutcome {
    let Ok(text) = std::str::from_utf8(data) else {
        return FuzzOutcome::NotText;
    };
    let problem = match Problem::from_yaml_str(text) {
        Ok(p) => Arc::new(p),
        Err(e) => {
            assert!(!e.field.is_empty(), "an error without a field: {e}");
            assert!(!e.message.is_empty(), "an error without a message: {e}");
            return FuzzOutcome::Refused;
        }
    };
    let seed = data
        .iter()
        .fold(0u64, |h, &b| h.rotate_left(5) ^ u64::from(b));
    let mut sim = Sim::new(problem.clone(), seed);
    if let Err(e) = check_episode(&sim) {
        // Seed 0 is checked at load time; another seed's task may not be drawable: a clean
        // error naming the randomization (what a reset raises).
        assert!(e.field.starts_with("randomize"), "{e}");
        sim.reset(0);
        check_episode(&sim).expect("seed 0 was drawn at load time");
    }
    let umax = problem.config().robot.max_wheel_speed;
    for k in 0..FUZZ_TICKS {
        if sim.done() {
            break;
        }
        let command = match k % 3 {
            0 => Command::Controller,
            1 => Command::Wheels(Wheels::new(umax, -umax)),
            _ => Command::Residual(Wheels::new(-2.0 * umax, 0.5 * umax)),
        };
        let rec = *sim.tick(command).expect("not done, finite command");
        for (name, v) in SIGNALS.iter().zip(rec.values()) {
            assert!(
                v.is_finite() || nan_by_definition(name),
                "{name} = {v} at tick {k}\n{text}"
            );
        }
    }
    let m = sim.metrics();
    assert!(
        m.values().iter().all(|v| v.is_finite()),
        "metrics {m:?}\n{text}"
    );
    for kind in [ActionKind::Gains, ActionKind::Residual] {
        let spec = Arc::new(EnvSpec::new(kind, &problem));
        if kind == ActionKind::Gains && !problem.law().is_set_by_gains() {
            // The gain action has no meaning for MPC: refused by name.
            let Err(e) = Env::new(problem.clone(), spec, seed) else {
                panic!("the gain env of an MPC problem was not refused\n{text}");
            };
            assert_eq!(e.arg, "problem", "{e:?}\n{text}");
            continue;
        }
        let mut env = Env::new(problem.clone(), spec.clone(), seed).expect("default spec");
        let mut obs = vec![0.0f32; spec.obs_dim()];
        if env.reset(seed, &mut obs).is_err() {
            continue; // a randomized seed whose task cannot be drawn: a clean error
        }
        let action = vec![1.0f32; spec.action_dim()];
        for _ in 0..4 {
            let out = env.step(&action, &mut obs).expect("a valid action");
            assert!(out.reward.is_finite(), "reward {}\n{text}", out.reward);
            assert!(obs.iter().all(|v| v.is_finite()), "obs {obs:?}\n{text}");
            if out.terminated || out.truncated {
                break;
            }
        }
    }
    FuzzOutcome::Ran
}

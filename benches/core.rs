//! Core speed: ticks per second on one core (the seed problem, EKF), the layers of a batch
//! step, and the planner's solve time. `cargo bench --bench core`.

use std::hint::black_box;
use std::path::PathBuf;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use diffsim::batch::{Autoreset, Batch, OwnedStepBuffers, Parallel};
use diffsim::config::Waypoint;
use diffsim::env::{ActionKind, EnvSpec};
use diffsim::planner::{Reference, Spline};
use diffsim::{Command, Problem, Sim};

fn problem(name: &str) -> Arc<Problem> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("diffsim_env/problems")
        .join(format!("{name}.yaml"));
    Arc::new(Problem::from_path(path).unwrap())
}

fn ticks(c: &mut Criterion) {
    let mut g = c.benchmark_group("ticks");
    for name in ["empty", "dead_reckoning"] {
        let p = problem(name);
        let n = p.n_ticks() as u64;
        g.throughput(Throughput::Elements(n));
        let mut sim = Sim::new(p, 0);
        let mut seed = 0;
        g.bench_function(format!("episode/{name}"), |b| {
            b.iter(|| {
                seed += 1;
                sim.reset(seed);
                black_box(sim.run())
            })
        });
        g.bench_function(format!("tick_checked/{name}"), |b| {
            b.iter(|| {
                seed += 1;
                sim.reset(seed);
                while !sim.done() {
                    black_box(sim.tick(Command::Controller).unwrap());
                }
            })
        });
    }
    g.finish();
}

fn planner(c: &mut Criterion) {
    let p = problem("empty");
    let cfg = p.config();
    let mut points: Vec<Waypoint> = vec![cfg.start];
    points.extend_from_slice(&cfg.planner.waypoints);
    points.push(cfg.goal);
    let mut g = c.benchmark_group("planner");
    g.bench_function("kkt_solve/3_segments", |b| {
        b.iter(|| black_box(Spline::fit(black_box(&points)).unwrap()))
    });
    g.bench_function("solve_and_sample/3_segments_401_samples", |b| {
        b.iter(|| black_box(Reference::plan(black_box(&points), 4.0, 0.01).unwrap()))
    });
    let eight = problem("figure_eight");
    let cfg8 = eight.config();
    let mut pts8: Vec<Waypoint> = vec![cfg8.start];
    pts8.extend_from_slice(&cfg8.planner.waypoints);
    pts8.push(cfg8.goal);
    g.bench_function("kkt_solve/8_segments", |b| {
        b.iter(|| black_box(Spline::fit(black_box(&pts8)).unwrap()))
    });
    g.finish();
}

/// The layers of a vector-environment step on one thread, as ticks per second at N (ticks
/// through the public, checked `Sim::tick`)
/// environments: whole episodes one after the other (each Sim stays in the cache: what
/// `batch_rollout` does), N Sims advanced one tick each in turn (the same ticks, each Sim
/// fetched from memory again: the cost of the layout), and `Batch::step` of the wheel
/// environment (actions, observation, reward, autoreset on top).
/// `cargo bench --bench core -- batch`.
fn batch(c: &mut Criterion) {
    let p = problem("empty");
    let mut g = c.benchmark_group("batch");
    g.sample_size(10);
    for n in [64usize, 1024, 8192] {
        g.throughput(Throughput::Elements(n as u64));
        // The same number of ticks as one step of N environments, as whole episodes.
        let mut sim = Sim::new(p.clone(), 0);
        let mut seed = 0;
        g.bench_function(format!("one_sim_in_cache/{n}"), |b| {
            b.iter(|| {
                for _ in 0..n {
                    if sim.done() {
                        seed += 1;
                        sim.reset(seed);
                    }
                    black_box(sim.tick(Command::Controller).is_ok());
                }
            })
        });
        let mut sims: Vec<Sim> = (0..n as u64).map(|s| Sim::new(p.clone(), s)).collect();
        g.bench_function(format!("n_sims_round_robin/{n}"), |b| {
            b.iter(|| {
                for (i, sim) in sims.iter_mut().enumerate() {
                    if sim.done() {
                        sim.reset(i as u64 + 1_000_000);
                    }
                    black_box(sim.tick(Command::Controller).is_ok());
                }
            })
        });
        let spec = Arc::new(EnvSpec::new(ActionKind::Wheels, &p));
        let mut batch = Batch::new(p.clone(), spec.clone(), n).unwrap();
        batch.set_parallel(Parallel::Never);
        let mut bufs = OwnedStepBuffers::new(n, spec.obs_dim());
        batch
            .reset(
                Some(&(0..n as u64).collect::<Vec<_>>()),
                None,
                &mut bufs.obs,
            )
            .unwrap();
        let actions = vec![0.3f32; n * 2];
        g.bench_function(format!("batch_step_wheels/{n}"), |b| {
            b.iter(|| {
                batch
                    .step(&actions, Autoreset::NextStep, bufs.view())
                    .unwrap();
            })
        });
    }
    g.finish();
}

criterion_group!(benches, ticks, planner, batch);
criterion_main!(benches);

//! Core speed: ticks per second on one core (the seed problem, EKF) and the planner's solve
//! time. `cargo bench --bench core`.

use std::hint::black_box;
use std::path::PathBuf;
use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use diffsim::config::Waypoint;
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

criterion_group!(benches, ticks, planner);
criterion_main!(benches);

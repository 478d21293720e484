//! Where a vector step's time goes beyond its ticks, in ns per tick, medians of repeats:
//! `cargo run --release --example vector_gap -- [problem.yaml] [wheels|gains] [repeats]
//! [all|rollout|one|batch]` (the last picks one part, for a profiler).
//!
//! - `rollout`: whole episodes of `Sim::run` on one thread (the bare tick; one `Sim`, hot in
//!   the cache); `rollout pool`: `batch::rollout` on every thread;
//! - `one env`: one `Env` stepped through whole episodes (the environment's own work per step:
//!   action, observation, reward; still hot in the cache);
//! - `batch N Never`: a `Batch` of N environments on the calling thread (the same work, each
//!   `Env` touched once per step: the difference from `one env` is memory traffic);
//!   `Always` / `Auto`: split over the threads always / when the work pays (the hand-off).
#[path = "common/args.rs"]
mod args;
use args::{median, Args};
use std::sync::Arc;
use std::time::Instant;

use diffsim::batch::{Autoreset, Batch, OwnedStepBuffers, Parallel};
use diffsim::env::{ActionKind, Env, EnvSpec};

fn main() {
    let mut args = Args::new();
    let path = args.path("diffsim_env/problems/empty.yaml");
    let kind = match args.path("wheels").as_str() {
        "gains" => ActionKind::Gains,
        _ => ActionKind::Wheels,
    };
    let repeats: usize = args.num(5);
    // Which parts to run (all by default): for a profiler, one of them.
    let only = args.path("all");
    let on = |part: &str| only == "all" || only == part;
    let p = Arc::new(diffsim::Problem::from_path(&path).expect("problem"));
    let spec = Arc::new(EnvSpec::new(kind, &p));
    let (a, d, dt) = (spec.action_dim(), spec.obs_dim(), spec.decision_ticks);
    println!(
        "{path}, {kind:?}: size of Sim {} B, Env {} B; {} ticks per step",
        std::mem::size_of::<diffsim::Sim>(),
        std::mem::size_of::<Env>(),
        dt
    );
    let action = |i: usize| ((i * 7919) % 200) as f32 / 100.0 - 1.0;
    let work = 2_000_000usize; // ticks per measurement
    let mut rows: Vec<(String, Vec<f64>)> = vec![];
    let mut add = |name: String, ns: f64| match rows.iter_mut().find(|r| r.0 == name) {
        Some(r) => r.1.push(ns),
        None => rows.push((name, vec![ns])),
    };
    let mut sink = 0.0;
    for r in 0..repeats {
        // rollout
        if on("rollout") {
            let mut sim = diffsim::Sim::new(p.clone(), 0);
            let (mut ticks, t0) = (0usize, Instant::now());
            let mut e = 0;
            while ticks < work {
                sim.reset(r as u64 * 100_000 + e);
                e += 1;
                sink += sim.run().tracking_cost;
                ticks += p.n_ticks();
            }
            add(
                "rollout (ns/tick)".into(),
                t0.elapsed().as_nanos() as f64 / ticks as f64,
            );
        }
        if on("one") {
            // one env
            let mut env = Env::new(p.clone(), spec.clone(), 0).unwrap();
            let mut obs = vec![0f32; d];
            let acts: Vec<f32> = (0..a * 257).map(action).collect();
            let (mut steps, t0) = (0usize, Instant::now());
            env.reset(r as u64, &mut obs).unwrap();
            while steps * dt < work {
                if env.is_over() {
                    env.reset_next(&mut obs).unwrap();
                }
                let i = steps % 257;
                sink += env
                    .step(&acts[i * a..(i + 1) * a], &mut obs)
                    .unwrap()
                    .reward;
                steps += 1;
            }
            add(
                "one env (ns/tick)".into(),
                t0.elapsed().as_nanos() as f64 / (steps * dt) as f64,
            );
        }
        if !on("batch") {
            continue;
        }
        // batches on one thread, then on the pool (both against the rollout on the pool)
        for (n, par) in [
            (64usize, Parallel::Never),
            (1024, Parallel::Never),
            (8192, Parallel::Never),
            (64, Parallel::Always),
            (256, Parallel::Never),
            (256, Parallel::Always),
            (1024, Parallel::Auto),
            (8192, Parallel::Auto),
        ] {
            if n == 1024 && par == Parallel::Auto {
                let rows = diffsim::batch::Rows::own(&p);
                let seeds: Vec<u64> = (0..(work / p.n_ticks()) as u64).collect();
                let mut out = vec![diffsim::metrics::EpisodeMetrics::default(); seeds.len()];
                let t0 = Instant::now();
                diffsim::batch::rollout(&rows, &seeds, &mut out);
                add(
                    "rollout pool (ns/tick)".into(),
                    t0.elapsed().as_nanos() as f64 / (seeds.len() * p.n_ticks()) as f64,
                );
            }
            let mut batch = Batch::new(p.clone(), spec.clone(), n).unwrap();
            batch.set_parallel(par);
            let mut out = OwnedStepBuffers::new(n, d);
            let seeds: Vec<u64> = (0..n as u64).collect();
            batch.reset(Some(&seeds), None, &mut out.obs).unwrap();
            let acts: Vec<f32> = (0..n * a * 7).map(action).collect();
            let calls = (work / (n * dt)).max(4);
            let t0 = Instant::now();
            for c in 0..calls {
                let i = c % 7;
                batch
                    .step(
                        &acts[i * n * a..(i + 1) * n * a],
                        Autoreset::NextStep,
                        out.view(),
                    )
                    .unwrap();
            }
            add(
                format!("batch {n} {par:?} (ns/tick)"),
                t0.elapsed().as_nanos() as f64 / (calls * n * dt) as f64,
            );
        }
    }
    let base = median(rows[0].1.clone()); // the first part run
    for (name, v) in rows {
        let m = median(v);
        println!("{name:>22}: {m:7.1}  (x{:.2} of rollout)", m / base);
    }
    println!("[{sink:.3}]");
}

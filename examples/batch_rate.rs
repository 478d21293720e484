//! Batch step throughput: `cargo run --release --example batch_rate -- [n] [steps]`.
use std::sync::Arc;
use std::time::Instant;

use diffsim::batch::{Autoreset, Batch, StepBuffers, METRICS_ROW};
use diffsim::env::{ActionKind, EnvSpec};

fn main() {
    let mut args = std::env::args().skip(1);
    let n: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(8192);
    let steps: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(100);
    let p = Arc::new(diffsim::Problem::from_path("diffsim_env/problems/empty.yaml").unwrap());
    let spec = Arc::new(EnvSpec::new(ActionKind::Wheels, &p));
    let d = spec.obs_dim();
    let mut batch = Batch::new(p, spec, n).unwrap();
    let (mut obs, mut fo) = (vec![0f32; n * d], vec![0f32; n * d]);
    let (mut rew, mut fm) = (vec![0f64; n], vec![0f64; n * METRICS_ROW]);
    let (mut te, mut tr, mut rs) = (vec![false; n], vec![false; n], vec![false; n]);
    let seeds: Vec<u64> = (0..n as u64).collect();
    batch.reset(Some(&seeds), None, &mut obs).unwrap();
    let actions: Vec<f32> = (0..n * 2)
        .map(|i| ((i * 7919) % 200) as f32 / 100.0 - 1.0)
        .collect();
    let mut rates = vec![];
    for _ in 0..5 {
        let t0 = Instant::now();
        for _ in 0..steps {
            let out = StepBuffers {
                obs: &mut obs,
                rewards: &mut rew,
                terminated: &mut te,
                truncated: &mut tr,
                final_obs: &mut fo,
                final_metrics: &mut fm,
                reset: &mut rs,
            };
            batch.step(&actions, Autoreset::NextStep, out).unwrap();
        }
        rates.push(t0.elapsed().as_secs_f64() / (steps * n) as f64 * 1e9);
    }
    rates.sort_by(f64::total_cmp);
    println!(
        "N={n}: median {:.1} ns per env-step (wall, all threads)",
        rates[2]
    );
}

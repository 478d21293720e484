//! Ticks per second of whole episodes on one core, median of repeats:
//! `cargo run --release --example tick_rate -- [problem.yaml] [episodes] [repeats]`.
#[path = "common/args.rs"]
mod args;
use args::Args;
use std::sync::Arc;
use std::time::Instant;

fn main() {
    let mut args = Args::new();
    let path = args.path("diffsim_env/problems/empty.yaml");
    let episodes: u64 = args.num(2000);
    let repeats: usize = args.num(7);
    let p = Arc::new(diffsim::Problem::from_path(&path).expect("problem"));
    let n = p.n_ticks() as f64;
    let mut sim = diffsim::Sim::new(p, 0);
    let mut rates = vec![];
    let mut sink = 0.0;
    for r in 0..repeats {
        let t0 = Instant::now();
        for e in 0..episodes {
            sim.reset(r as u64 * episodes + e);
            sink += sim.run().tracking_cost;
        }
        rates.push(episodes as f64 * n / t0.elapsed().as_secs_f64());
    }
    rates.sort_by(f64::total_cmp);
    println!(
        "{path}: median {:.2} M ticks/s (min {:.2}, max {:.2}) [{sink:.3}]",
        rates[repeats / 2] / 1e6,
        rates[0] / 1e6,
        rates[repeats - 1] / 1e6
    );
}

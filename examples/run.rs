//! Run a whole problem from Rust and print its metrics:
//! `cargo run --release --example run -- diffsim_env/problems/empty.yaml [seed]`.
#[path = "common/args.rs"]
mod args;
use args::Args;
use std::sync::Arc;

fn main() {
    let mut args = Args::new();
    let path = args.path("diffsim_env/problems/empty.yaml");
    let seed: u64 = args.num(0);
    let problem = match diffsim::Problem::from_path(&path) {
        Ok(p) => Arc::new(p),
        Err(e) => {
            eprintln!("error: {path}: {e}");
            std::process::exit(2);
        }
    };
    let (log, m) = match diffsim::simulate(problem, seed) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    };
    println!("problem {path}, seed {seed}, {} ticks", log.len());
    println!("tracking_cost {:.6}", m.tracking_cost);
    println!("rms_pos       {:.6} m", m.rms_pos);
    println!("rms_heading   {:.6} rad", m.rms_heading);
    println!("final_error   {:.6} m", m.final_error);
    println!("collided      {}", m.collided);
}

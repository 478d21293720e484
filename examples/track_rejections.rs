//! How often a randomized problem redraws its tracks, and why:
//! `cargo run --release --example track_rejections -- [problem.yaml] [first_seed] [seeds]`.
#[path = "common/args.rs"]
mod args;
use args::Args;
use diffsim::randomize::Reject;
use diffsim::Problem;

fn main() {
    let mut args = Args::new();
    let path = args.path("diffsim_env/problems/random_tracks.yaml");
    let first: u64 = args.num(0);
    let n: u64 = args.num(10_000);
    let p = Problem::from_path(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let Some(s) = p.draw_stats(first..first + n) else {
        panic!("{path}: no randomize section");
    };
    let rejected: u64 = s.rejected.iter().sum();
    println!(
        "{path}, seeds {first}..{}: {} episodes, {} draws, {rejected} rejected ({:.2}% of draws), \
         {} episodes without a task",
        first + n,
        s.episodes,
        s.draws,
        100.0 * rejected as f64 / s.draws as f64,
        s.failed
    );
    for (r, k) in Reject::ALL.iter().zip(s.rejected) {
        println!(
            "  {:<13} {k:>7}  ({:.3}% of draws)",
            r.name(),
            100.0 * k as f64 / s.draws as f64
        );
    }
}

//! The cost of one MPC tick against one geometric tick, side by side on one core: whole
//! episodes of the same tasks, the two controllers alternated repeat by repeat, medians.
//! `cargo run --release --example mpc_tick -- [episodes] [repeats] [mpc problem]` (the last,
//! a path, in place of the bundled `random_tracks_mpc`: an MPC variant's).
use std::sync::Arc;
use std::time::Instant;

use diffsim::{Problem, Sim};

fn per_tick(p: &Arc<Problem>, seeds: std::ops::Range<u64>, sink: &mut f64) -> f64 {
    let mut sim = Sim::new(p.clone(), 0);
    let (mut ticks, t0) = (0, Instant::now());
    for s in seeds {
        sim.reset(s);
        let m = sim.run();
        *sink += m.tracking_cost;
        ticks += m.ticks;
    }
    t0.elapsed().as_secs_f64() / ticks as f64
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let mut args = std::env::args().skip(1);
    let episodes: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(200);
    let repeats: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(7);
    let load =
        |n: &str| Arc::new(Problem::from_path(format!("diffsim_env/problems/{n}.yaml")).unwrap());
    let mpc = match args.next() {
        Some(path) => Arc::new(Problem::from_path(&path).unwrap()),
        None => load("random_tracks_mpc"),
    };
    let geo = load("random_tracks_tuned");
    let (mut tg, mut tm, mut ratio) = (vec![], vec![], vec![]);
    let mut sink = 0.0;
    for r in 0..repeats {
        let seeds = 5_000_000_000 + r * episodes..5_000_000_000 + (r + 1) * episodes;
        let g = per_tick(&geo, seeds.clone(), &mut sink);
        let m = per_tick(&mpc, seeds, &mut sink);
        tg.push(g);
        tm.push(m);
        ratio.push(m / g);
    }
    println!(
        "random_tracks, {episodes} episodes x {repeats} repeats, one core: geometric tick {:.3} us, \
         MPC tick {:.2} us (horizon {}), ratio {:.0} (medians) [{sink:.3}]",
        1e6 * median(tg),
        1e6 * median(tm),
        mpc.config().controller.mpc().unwrap().horizon,
        median(ratio)
    );
}

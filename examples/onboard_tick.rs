//! What a robot runs against the simulator's whole tick, on one core: the [`Onboard`] step
//! (filter, reference, law) fed recorded readings, the plant alone (sensors and robot) fed
//! recorded commands, and the simulator's tick, whole episodes of the same tasks, alternated
//! repeat by repeat, medians. The onboard step should cost the tick minus the plant.
//! `cargo run --release --example onboard_tick -- [problem.yaml] [episodes] [repeats]`.
#[path = "common/args.rs"]
mod args;
use args::{median, Args};
use std::sync::Arc;
use std::time::Instant;

use diffsim::{Command, Onboard, Problem, Readings, Sim, Wheels};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// One episode's readings and commands, as the simulator logged them.
struct Recorded {
    task: Arc<Problem>,
    seed: u64,
    readings: Vec<Readings>,
    commands: Vec<Wheels>,
}

fn record(p: &Arc<Problem>, seed: u64) -> Recorded {
    let task = p.episode(seed);
    let mut sim = Sim::new(task.clone(), seed);
    let (mut readings, mut commands) = (vec![], vec![]);
    while !sim.done() {
        let r = *sim.tick(Command::Controller).expect("tick");
        readings.push(Readings {
            encoders: r.u_hat,
            pose: Some(r.meas),
        });
        commands.push(r.cmd);
    }
    Recorded {
        task,
        seed,
        readings,
        commands,
    }
}

fn main() {
    let mut args = Args::new();
    let path = args.path("diffsim_env/problems/random_tracks.yaml");
    let episodes: u64 = args.num(100);
    let repeats: usize = args.num(7);
    let p = Arc::new(Problem::from_path(&path).expect("problem"));
    let eps: Vec<Recorded> = (0..episodes).map(|s| record(&p, s)).collect();
    let ticks: usize = eps.iter().map(|e| e.readings.len()).sum();
    let mut sink = 0.0;
    let (mut tick, mut onboard, mut plant) = (vec![], vec![], vec![]);
    let mut boards: Vec<Onboard> = eps
        .iter()
        .map(|e| Onboard::new(e.task.clone()).expect("one task"))
        .collect();
    for _ in 0..repeats {
        let t0 = Instant::now();
        for e in &eps {
            let mut sim = Sim::new(e.task.clone(), e.seed);
            sink += sim.run().tracking_cost;
        }
        tick.push(t0.elapsed().as_secs_f64() / ticks as f64);

        let t0 = Instant::now();
        for (e, b) in eps.iter().zip(&mut boards) {
            b.reset();
            for r in &e.readings {
                sink += b.step(r, Command::Controller).expect("step").wheels.r;
            }
        }
        onboard.push(t0.elapsed().as_secs_f64() / ticks as f64);

        // The plant alone: the sensors' draws from the truth and the robot's step, in the
        // simulator's order, fed the recorded commands.
        let t0 = Instant::now();
        for e in &eps {
            let m = e.task.models();
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(e.seed);
            let mut state = diffsim::robot::RobotState {
                pose: e.task.start_pose(),
                wheels: Wheels::ZERO,
                ..Default::default()
            };
            for c in &e.commands {
                let enc = m.sensors.encoders(state.wheels, &mut rng);
                let z = m.sensors.pose(&state.pose, &mut rng);
                sink += enc.r + z.x;
                m.robot.step(&mut state, *c, &mut rng);
            }
            sink += state.pose.x;
        }
        plant.push(t0.elapsed().as_secs_f64() / ticks as f64);
    }
    let (t, o, pl) = (median(tick), median(onboard), median(plant));
    println!(
        "{path}: {episodes} episodes, {ticks} ticks, medians of {repeats}\n\
         simulator tick  {:7.1} ns\n\
         plant alone     {:7.1} ns (sensors and robot)\n\
         tick - plant    {:7.1} ns\n\
         onboard step    {:7.1} ns ({:.2}x the tick minus the plant) [{sink:.3}]",
        t * 1e9,
        pl * 1e9,
        (t - pl) * 1e9,
        o * 1e9,
        o / (t - pl)
    );
}

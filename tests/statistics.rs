//! Statistical parity with the established implementation on the seed problem (slip and all
//! noise on): over many seeds the mean RMS position error, final error and RMS heading error
//! must agree with the 300-seed figures of tests/data/seed_noisy_stats.csv within three
//! standard errors of the difference of the two means.

mod common;

use common::{data, problem, read_csv};
use diffsim::Sim;

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0);
    (m, var.sqrt())
}

#[test]
fn seed_problem_statistics_match_the_established_implementation() {
    let p = problem(data("seed_noisy.yaml"));
    let golden = read_csv(data("seed_noisy_stats.csv"));
    let seeds = 2400u64;
    let (mut rms_pos, mut fin, mut rms_head, mut saturated) = (vec![], vec![], vec![], vec![]);
    let mut sim = Sim::new(p.clone(), 0);
    for seed in 0..seeds {
        sim.reset(seed);
        let mut sat = 0usize;
        // The established implementation pairs each pose with the reference of its tick (the
        // legacy pairing, see diffsim::metrics).
        let (mut pos2, mut head2) = (0.0, 0.0);
        while !sim.done() {
            let rec = sim.tick(diffsim::Command::Controller).unwrap();
            sat += usize::from(rec.cmd.r.abs() >= 40.0) + usize::from(rec.cmd.l.abs() >= 40.0);
            pos2 += rec.error_legacy.pos2;
            head2 += rec.error_legacy.heading2;
        }
        let m = sim.metrics();
        let n = m.ticks as f64;
        assert!((m.tracking_cost_legacy - (pos2 + head2) / n).abs() < 1e-12);
        rms_pos.push((pos2 / n).sqrt());
        fin.push(m.final_error);
        rms_head.push((head2 / n).sqrt());
        saturated.push(sat as f64);
    }
    for (name, ours) in [
        ("rms_pos_err", &rms_pos),
        ("final_pos_err", &fin),
        ("rms_heading_err", &rms_head),
        ("n_saturated_cmd_samples", &saturated),
    ] {
        let (gm, gs) = mean_std(&golden[name]);
        let (om, os) = mean_std(ours);
        let se = (gs * gs / golden[name].len() as f64 + os * os / ours.len() as f64).sqrt();
        let z = (om - gm) / se;
        eprintln!("{name}: ours {om:.4} (std {os:.4}, n {seeds}), golden {gm:.4} (std {gs:.4}, n 300), z = {z:.2}");
        assert!(
            z.abs() < 3.0,
            "{name}: ours {om} vs golden {gm}, {z:.2} standard errors"
        );
    }
}

//! Rebuilding a batch from its history (pickling): the copy continues bit for bit, across
//! episode ends, masked resets and the trimming of the action record.

mod common;

use std::sync::Arc;

use common::{bundled, problem};
use diffsim::batch::{Autoreset, Batch, OwnedStepBuffers};
use diffsim::env::{ActionKind, EnvSpec};

type Bufs = OwnedStepBuffers;

fn step(bufs: &mut Bufs, b: &mut Batch, actions: &[f32], mode: Autoreset) {
    b.step(actions, mode, bufs.view()).unwrap();
}

fn actions(step: usize, n: usize, a: usize) -> Vec<f32> {
    (0..n * a)
        .map(|j| (((step * 31 + j * 17) % 101) as f32 / 50.0) - 1.0)
        .collect()
}

#[test]
fn a_replayed_batch_continues_bit_for_bit() {
    let p = problem(bundled("random_tracks"));
    for (kind, mode) in [
        (ActionKind::Wheels, Autoreset::NextStep),
        (ActionKind::Gains, Autoreset::SameStep),
    ] {
        let mut spec = EnvSpec::new(kind, &p);
        spec.decision_ticks = 4;
        let spec = Arc::new(spec);
        let (n, d, a) = (6, spec.obs_dim(), spec.action_dim());
        let mut b = Batch::new(p.clone(), spec.clone(), n).unwrap();
        let mut bufs = Bufs::new(n, d);
        let seeds: Vec<u64> = (10..10 + n as u64).collect();
        b.reset(Some(&seeds), None, &mut bufs.obs).unwrap();
        let mut ended = 0;
        // Long enough for several episodes each and for the record to be trimmed.
        for s in 0..700 {
            if s == 333 {
                // A masked reset of two sub-environments mid-episode.
                let mask = [true, false, false, true, false, false];
                b.reset(None, Some(&mask), &mut bufs.obs).unwrap();
            }
            step(&mut bufs, &mut b, &actions(s, n, a), mode);
            ended += bufs
                .terminated
                .iter()
                .chain(&bufs.truncated)
                .filter(|&&x| x)
                .count();
            if s % 97 == 50 {
                let mut copy = Batch::new(p.clone(), spec.clone(), n).unwrap();
                copy.replay(&b.history(), b.pending()).unwrap();
                assert_eq!(copy.history(), b.history());
                let (mut x, mut y) = (b.clone(), copy);
                let (mut bx, mut by) = (Bufs::new(n, d), Bufs::new(n, d));
                for t in 0..150 {
                    let act = actions(1000 + t, n, a);
                    step(&mut bx, &mut x, &act, mode);
                    step(&mut by, &mut y, &act, mode);
                    assert_eq!(bx.obs, by.obs, "step {s} + {t}");
                    assert_eq!(
                        (&bx.rewards, &bx.terminated, &bx.truncated),
                        (&by.rewards, &by.terminated, &by.truncated)
                    );
                    assert_eq!(
                        bx.final_metrics
                            .iter()
                            .map(|v| v.to_bits())
                            .collect::<Vec<_>>(),
                        by.final_metrics
                            .iter()
                            .map(|v| v.to_bits())
                            .collect::<Vec<_>>()
                    );
                }
            }
        }
        assert!(ended >= 2 * n, "{ended} episode ends");
    }
}

//! Task and domain randomization: a `randomize:` section of the problem turns one problem into
//! a distribution of episodes, each a function of its seed only.
//!
//! ```yaml
//! randomize:
//!   track:                     # random reference tracks (omit to keep the problem's own)
//!     waypoints: [2, 5]        # interior waypoints, inclusive range
//!     spread: 0.8              # fraction of the (inset) bounds the points may use, (0, 1]
//!     margin: 0.3              # m kept clear of the bounds
//!     min_step: 0.3            # m, least distance between consecutive points
//!     heading_prob: 0.3        # chance that a waypoint (and the goal) fixes its heading
//!     speed: 0.5               # peak wheel speed needed, as a fraction of the limit, (0, 1]
//!     settle: 1.0              # s simulated after the planner's time
//!   start_heading: [-3.1416, 3.1416]   # rad, uniform
//!   robot:                     # the true robot, around the estimator's model
//!     wheel_radius: [0.97, 1.03]       # factor on estimator.wheel_radius
//!     base_diameter: [0.97, 1.03]      # factor on estimator.base_diameter
//!     slip: [0.0, 0.2]                 # slip_r and slip_l, each uniform
//!     time_constant: [0.02, 0.1]       # s
//!   noise: [0.5, 1.5]          # factor on every sensor noise std (and the EKF's R)
//! ```
//!
//! Every part is optional. For each episode seed a separate random stream (independent of the
//! simulation's) draws the task: the start heading, the robot, the noise, then the track (it
//! starts at the problem's start; its last point is the goal). The track's planner time `T`
//! is the shortest (in whole ticks) for which the wheel speed the reference needs,
//! `v_d (1 + |kappa| L/2) / r`, stays within `speed * max_wheel_speed` (true robot's `r`, `L`),
//! so every track is feasible; `sim_time = T + settle`. A track is drawn again ([`Reject`]
//! names why; `Problem::draw_stats` counts it) when it needs more than
//! [`MAX_TURN_FACTOR`] times the wheel speed of a straight track of its length (a sharp turn);
//! when its sampled reference turns faster than the robot can: the heading step between two
//! consecutive samples must stay within `speed` of the robot's turn limit per tick,
//! `speed x 2 r u_max / L x dt` (the same fraction the wheel-speed rule uses; 0.6 x 0.5 = 0.3
//! rad for random_tracks), checked on the samples because at a cusp the tangent flips between
//! two of them while the analytic `omega` beside it reads small; when its reference speed dips
//! towards zero between the start ramp and the final stop (below [`MIN_SPEED_FRACTION`] of
//! the smaller of its peaks before and after); or when its reference leaves the bounds or hits
//! an obstacle. After [`MAX_TRACK_TRIES`] draws the episode is an error that says so (never a
//! silent fallback). A problem whose randomization cannot draw the task of seed 0 is refused
//! when it is loaded; another seed that cannot raises when an episode is reset with it.
//!
//! Every range is checked against the physical limits of [`crate::limits`] for the values it
//! produces (e.g. `estimator.wheel_radius` times the `wheel_radius` factors), and a track
//! has at most [`crate::limits::MAX_RANDOM_WAYPOINTS`] interior waypoints.

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

pub use crate::config::randomize::{
    Count, RandomizeConfig, Range, RobotRandomization, TrackConfig,
};
use crate::config::{ProblemConfig, Waypoint, MAX_REFERENCE_SAMPLES, MAX_TICKS};
use crate::error::ConfigError;
use crate::model::planner::{curvature, s_curve, Reference, Spline};
use crate::model::world::World;

/// Tracks drawn per episode before the episode is an error.
pub const MAX_TRACK_TRIES: usize = 100;
/// A track may need at most this many times the wheel speed of a straight track of its length.
pub const MAX_TURN_FACTOR: f64 = 2.0;
/// Between its start ramp and its final stop a track's reference speed stays above this
/// fraction of the smaller of its peaks before and after (see
/// [`crate::model::planner::Reference::speed_dip`]). Of 50,000 random_tracks tasks drawn
/// without this rule (seeds from 11e9), 55 dipped below it, 53 of them through a cusp that the
/// heading-step rule rejects too; slowdowns into sharp turns keep more.
pub const MIN_SPEED_FRACTION: f64 = 0.02;

/// The sampler: a problem's task for each episode seed.
impl RandomizeConfig {
    /// The task of the episode with `seed`, drawn from `base` (the problem this section
    /// belongs to): its configuration, and its reference when the track was drawn (already
    /// planned and checked; otherwise the configuration's own is to be planned).
    pub fn draw(
        &self,
        base: &ProblemConfig,
        seed: u64,
        stats: &mut DrawStats,
    ) -> Result<Drawn, ConfigError> {
        // A stream of its own, so that the task does not shift the simulation's noise.
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x7A5C_0FF1_CE00_D1CE);
        let mut cfg = base.clone();
        cfg.randomize = None;
        // MPC's model keeps the nominal motor lag, never the drawn robot's.
        if let Some(mut m) = cfg.controller.mpc() {
            m.time_constant.get_or_insert(cfg.robot.time_constant);
            cfg.controller.mpc = Some(m);
        }

        if let Some(r) = &self.start_heading {
            let th = r.sample(&mut rng);
            let old = cfg.start.heading.unwrap_or(0.0);
            cfg.start.heading = Some(th);
            // The estimator's start keeps its offset from the true start.
            if let Some(e) = cfg.estimator.start {
                let eh = e.heading.unwrap_or(0.0);
                cfg.estimator.start = Some(Waypoint::with_heading(e.x, e.y, eh + th - old));
            }
        }
        if let Some(r) = &self.robot {
            let e = &cfg.estimator;
            if let Some(x) = &r.wheel_radius {
                cfg.robot.wheel_radius = e.wheel_radius * x.sample(&mut rng);
            }
            if let Some(x) = &r.base_diameter {
                cfg.robot.base_diameter = e.base_diameter * x.sample(&mut rng);
            }
            if let Some(x) = &r.slip {
                cfg.robot.slip_r = x.sample(&mut rng);
                cfg.robot.slip_l = x.sample(&mut rng);
            }
            if let Some(x) = &r.time_constant {
                cfg.robot.time_constant = x.sample(&mut rng);
            }
        }
        if let Some(n) = &self.noise {
            let k = n.sample(&mut rng);
            let e = &mut cfg.estimator;
            e.noise_pos *= k;
            e.noise_angle *= k;
            e.enc_angle_noise *= k;
            if let Some(s) = &mut cfg.sensors {
                s.scale(k);
            }
        }
        if let Some(t) = &self.track {
            let world = World::from_config(&cfg.environment);
            let radius = 0.5 * cfg.robot.base_diameter;
            let v_top = cfg.robot.max_wheel_speed * cfg.robot.wheel_radius;
            let mut here = DrawStats::default();
            for _ in 0..MAX_TRACK_TRIES {
                let drawn = draw_track(&cfg, t, &world, radius, v_top, &mut rng);
                here.count(&drawn);
                if let Ok(track) = drawn {
                    stats.add(&here);
                    cfg.planner.waypoints = track.waypoints;
                    cfg.goal = track.goal;
                    cfg.planner.time = track.time;
                    cfg.sim_time = track.time + t.settle;
                    // The track's reference is already planned (and checked): no second solve.
                    return Ok(Drawn {
                        config: cfg,
                        reference: Some(track.reference),
                    });
                }
            }
            stats.add(&here);
            return Err(ConfigError::new(
                "randomize.track",
                format!(
                    "no feasible track for seed {seed} in {MAX_TRACK_TRIES} draws (rejected: \
                     {}); loosen waypoints, spread, min_step or speed",
                    here.reasons()
                ),
            ));
        }
        Ok(Drawn {
            config: cfg,
            reference: None,
        })
    }
}

/// A drawn task: its configuration, and its reference if the track was drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct Drawn {
    pub config: ProblemConfig,
    pub reference: Option<Reference>,
}

/// Why a drawn track was rejected and drawn again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reject {
    /// Points could not be placed `min_step` apart, or the spline through them failed.
    Degenerate,
    /// A wheel-speed need above [`MAX_TURN_FACTOR`] times a straight track's.
    SharpTurn,
    /// The reference would need more samples or ticks than a problem may have.
    TooLong,
    /// The heading steps between two samples by more than `speed` times the turn limit.
    HeadingStep,
    /// The speed dips below [`MIN_SPEED_FRACTION`] of its peak between start and stop.
    SpeedDip,
    /// The reference leaves the bounds or hits an obstacle.
    Collides,
}

impl Reject {
    pub const ALL: [Reject; 6] = [
        Reject::Degenerate,
        Reject::SharpTurn,
        Reject::TooLong,
        Reject::HeadingStep,
        Reject::SpeedDip,
        Reject::Collides,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Reject::Degenerate => "degenerate",
            Reject::SharpTurn => "sharp_turn",
            Reject::TooLong => "too_long",
            Reject::HeadingStep => "heading_step",
            Reject::SpeedDip => "speed_dip",
            Reject::Collides => "collides",
        }
    }
}

/// Counts of track draws: accepted, rejected by reason, and episodes that found none.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct DrawStats {
    pub episodes: u64,
    /// Episodes whose task could not be drawn in [`MAX_TRACK_TRIES`].
    pub failed: u64,
    pub draws: u64,
    /// Rejected draws, indexed as [`Reject::ALL`].
    pub rejected: [u64; 6],
}

impl DrawStats {
    fn count(&mut self, drawn: &Result<Track, Reject>) {
        self.draws += 1;
        if let Err(r) = drawn {
            self.rejected[Reject::ALL.iter().position(|x| x == r).expect("listed")] += 1;
        }
    }

    fn add(&mut self, other: &DrawStats) {
        self.draws += other.draws;
        for (a, b) in self.rejected.iter_mut().zip(other.rejected) {
            *a += b;
        }
    }

    /// `name count` for every reason that occurred.
    fn reasons(&self) -> String {
        Reject::ALL
            .iter()
            .zip(self.rejected)
            .filter(|(_, n)| *n > 0)
            .map(|(r, n)| format!("{} {n}", r.name()))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

struct Track {
    waypoints: Vec<Waypoint>,
    goal: Waypoint,
    time: f64,
    reference: Reference,
}

/// One random track, or why it was rejected.
fn draw_track(
    cfg: &ProblemConfig,
    t: &TrackConfig,
    world: &World,
    radius: f64,
    v_top: f64,
    rng: &mut Xoshiro256PlusPlus,
) -> Result<Track, Reject> {
    let env = &cfg.environment;
    let (cx, cy) = (0.5 * (env.min.x + env.max.x), 0.5 * (env.min.y + env.max.y));
    let hw = 0.5 * (env.max.x - env.min.x - 2.0 * t.margin) * t.spread;
    let hh = 0.5 * (env.max.y - env.min.y - 2.0 * t.margin) * t.spread;
    let n = t.waypoints.min + (rng.random::<u32>() % (t.waypoints.max - t.waypoints.min + 1));
    let mut points = vec![cfg.start];
    for _ in 0..=n {
        let prev = *points.last().expect("start");
        let mut p = None;
        for _ in 0..50 {
            let x = cx + hw * (2.0 * rng.random::<f64>() - 1.0);
            let y = cy + hh * (2.0 * rng.random::<f64>() - 1.0);
            if (x - prev.x).hypot(y - prev.y) >= t.min_step {
                p = Some((x, y));
                break;
            }
        }
        let (x, y) = p.ok_or(Reject::Degenerate)?;
        let heading = (rng.random::<f64>() < t.heading_prob)
            .then(|| (y - prev.y).atan2(x - prev.x) + 0.5 * (2.0 * rng.random::<f64>() - 1.0));
        points.push(Waypoint { x, y, heading });
    }
    let spline = Spline::fit(&points).map_err(|_| Reject::Degenerate)?;
    // The wheel speed the reference needs, v (1 + |kappa| L / 2) / r, scales as 1 / T: find
    // it for T = 1 on a dense grid and pick the T that brings it to `speed` of the limit.
    let half_base = 0.5 * cfg.robot.base_diameter;
    let grid = 400 * (points.len() - 1);
    let mut need = 0.0f64;
    let mut length = 0.0;
    let mut last = spline.eval(0.0).p;
    for i in 0..=grid {
        let tau = i as f64 / grid as f64;
        let (u, du, _) = s_curve(tau);
        let e = spline.eval(u);
        let [x1, y1] = e.d1;
        let speed = x1.hypot(y1);
        let kappa = curvature(e.d1, e.d2);
        need = need.max(speed * du * (1.0 + kappa.abs() * half_base));
        length += (e.p[0] - last[0]).hypot(e.p[1] - last[1]);
        last = e.p;
    }
    // A straight track needs the S-curve's peak-to-mean ratio 1.875 times its length; a track
    // needing much more turns sharply somewhere (a cusp): draw another.
    if !(need.is_finite() && length > 0.0) {
        return Err(Reject::Degenerate);
    }
    if need > MAX_TURN_FACTOR * 1.875 * length {
        return Err(Reject::SharpTurn);
    }
    let dt = cfg.time_step;
    let limit = t.speed * v_top;
    // Too slow a robot for this track: its reference would not fit in a problem.
    let fits = |time: f64| {
        time / dt <= MAX_REFERENCE_SAMPLES as f64 && (time + t.settle) / dt <= MAX_TICKS as f64
    };
    let mut time = (need / limit / dt).ceil().max(1.0) * dt;
    if !fits(time) {
        return Err(Reject::TooLong);
    }
    // The grid can miss a sharp peak between its points: check the samples themselves and
    // stretch the time until they are within the limit too. Only the need is computed here,
    // sample by sample: a long track's reference has up to millions of samples, and building
    // it for every check (with its headings) is what made undrawable tracks cost seconds.
    let sampled_need = |time: f64| {
        let (steps, big_t) = Reference::steps(time, dt);
        (0..=steps)
            .map(|i| {
                let (s, _) = Reference::sample_at(&spline, i as f64 * dt, big_t);
                s.v * (1.0 + s.kappa.abs() * half_base)
            })
            .fold(0.0, f64::max)
    };
    for _ in 0..4 {
        let need_here = sampled_need(time);
        if need_here <= limit {
            break;
        }
        // The need scales as 1 / T: at T = 1 the samples need `need_here * time`. A peak the
        // grid missed that is sharper than the turn factor allows is a cusp, which would
        // stretch the track to hours (seed 7,000,000,306 of random_tracks: 7199 s): draw
        // another track.
        if need_here * time > MAX_TURN_FACTOR * 1.875 * length {
            return Err(Reject::SharpTurn);
        }
        time = (time * need_here / limit / dt).ceil() * dt;
        if !fits(time) {
            return Err(Reject::TooLong);
        }
    }
    let reference = Reference::sample(&spline, time, dt, points[0].heading.unwrap_or(0.0));
    // The samples, not only the analytic omega: at a cusp the tangent flips between two
    // samples while omega next to it reads small (seed 11,000,000,074 of random_tracks before
    // this rule: 1.20 -> 4.31 rad in one tick at 0.0006 m/s, omega 8.9 rad/s).
    if reference.max_heading_step().0 > t.speed * cfg.robot.max_turn_rate() * dt {
        return Err(Reject::HeadingStep);
    }
    if reference.speed_dip(MIN_SPEED_FRACTION).is_some() {
        return Err(Reject::SpeedDip);
    }
    let clear = reference.samples().iter().all(|s| {
        !world.collides(s.x, s.y, radius)
            && [s.x, s.y, s.theta, s.v, s.omega]
                .iter()
                .all(|v| v.is_finite())
    });
    if !clear {
        return Err(Reject::Collides);
    }
    let goal = points.pop().expect("goal");
    Ok(Track {
        waypoints: points[1..].to_vec(),
        goal,
        time,
        reference,
    })
}

//! Exact derivatives of a simulation: the simulator's own tick ([`crate::sim::tick`]: the same
//! sensors, estimator, law, robot and metrics code as [`crate::sim::Sim`]) run over
//! [`Dual<N>`] instead of `f64`, with the law's differentiable form
//! ([`crate::control::ControlLaw::differentiable`]).
//!
//! Chosen parameters ([`Param`]) are seeded as the dual directions; everything else stays a
//! constant. The random draws are held fixed (the same seed gives the same `xi` and `z`), and
//! slip and noise enter as `eps = s xi`, `n = sigma z`, so the derivatives with respect to
//! slip half-widths and noise levels are those of the reparameterized simulation. The value
//! parts equal the plain `f64` run bit for bit. A clip that is active passes no derivative;
//! the derivative of a collision flag is zero.
//!
//! One pass gives all `P` partials; `P` is padded to the next supported size
//! ([`SUPPORTED_SIZES`]).

use std::sync::Arc;

use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;

use crate::config::Gains;
use crate::control::Seen;
use crate::error::ConfigError;
use crate::math::{Pose, Wheels};
use crate::metrics::MetricsAccumulator;
use crate::model::estimator::Estimator;
use crate::model::params::{Param, PhysParams};
use crate::model::robot::{Robot, RobotState};
use crate::model::sensors::Sensors;
use crate::problem::Problem;
use crate::real::Dual;
use crate::sim::{tick, Models};

/// The metrics differentiated, in this order (a new one goes at the end: callers index them).
pub const SENS_METRICS: [&str; 5] = [
    "tracking_cost",
    "rms_pos",
    "rms_heading",
    "final_error",
    "tracking_cost_legacy",
];

/// Numbers of directions compiled in; a request is padded to the next one.
pub const SUPPORTED_SIZES: [usize; 10] = [1, 2, 3, 4, 6, 8, 10, 12, 16, 20];

/// Most seeds x ticks one call may ask for (about 10 s of one core at 20 directions).
pub const MAX_WORK: usize = 200_000_000;

/// Most seeds one call takes.
pub const MAX_SEEDS: usize = 100_000;

/// Most numbers the trajectories of one call may hold (seeds x ticks x 3 x parameters, twice;
/// 8 bytes each: 800 MB).
pub const MAX_TRAJECTORY_VALUES: usize = 50_000_000;

/// One episode's values and derivatives.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSensitivity {
    /// [`SENS_METRICS`] values.
    pub metrics: [f64; SENS_METRICS.len()],
    /// `d metric / d param`, `[param][metric]`.
    pub metrics_jac: Vec<[f64; SENS_METRICS.len()]>,
    /// The true pose after every tick (when asked for).
    pub poses: Vec<Pose>,
    /// `d pose_k / d param`, `[tick][param]` of `[x, y, theta]`.
    pub poses_jac: Vec<Vec<[f64; 3]>>,
    /// The estimate the controller used at every tick, and its Jacobian (like `poses`).
    pub estimates: Vec<Pose>,
    pub estimates_jac: Vec<Vec<[f64; 3]>>,
    pub collided: bool,
}

/// What to differentiate and where.
#[derive(Debug, Clone)]
pub struct SensitivityRequest {
    pub params: Vec<Param>,
    /// Gains to use instead of the problem's.
    pub gains: Option<Gains>,
    /// Also the pose after every tick and its Jacobian.
    pub trajectories: bool,
}

impl SensitivityRequest {
    fn check(&self) -> Result<(), ConfigError> {
        if self.params.is_empty() || self.params.len() > Param::ALL.len() {
            return Err(ConfigError::new(
                "params",
                format!(
                    "expected 1 to {} parameter names, got {}",
                    Param::ALL.len(),
                    self.params.len()
                ),
            ));
        }
        for (i, p) in self.params.iter().enumerate() {
            if self.params[..i].contains(p) {
                return Err(ConfigError::new(
                    "params",
                    format!("{} is named twice", p.name()),
                ));
            }
        }
        if let Some(g) = &self.gains {
            g.validate("gains")?;
        }
        Ok(())
    }
}

/// The parameters of `problem` with the request's gains, as `Dual<N>` with direction `i`
/// seeded for `params[i]`.
fn seeded<const N: usize>(base: &PhysParams, params: &[Param]) -> PhysParams<Dual<N>> {
    let mut d = PhysParams::<Dual<N>>::lift(base);
    for (i, &p) in params.iter().enumerate() {
        *d.get_mut(p) = Dual::var(base.get(p), i);
    }
    d
}

/// One episode over `Dual<N>`, with the problem's law: the simulator's own tick
/// ([`crate::sim::tick`]) over dual numbers.
fn episode<const N: usize>(
    problem: &Arc<Problem>,
    req: &SensitivityRequest,
    seed: u64,
) -> Result<EpisodeSensitivity, ConfigError> {
    let ep = problem.episode(seed);
    let cfg = ep.config();
    let mut base = PhysParams::from_config(cfg);
    if let Some(g) = req.gains {
        base.gains = g.into();
    }
    let pd = seeded::<N>(&base, &req.params);
    let robot = Robot::from_params(&pd, cfg);
    let sensors = Sensors::from_params(&pd, cfg);
    let estimator = Estimator::from_params(&pd, cfg);
    let models = Models {
        robot: &robot,
        sensors: &sensors,
        estimator: &estimator,
    };
    let mut law = ep.law().differentiable(&pd, cfg)?;
    let mut state = RobotState {
        pose: Pose::lift(ep.start_pose()),
        wheels: Wheels::lift(Wheels::ZERO),
        in_flight: Default::default(),
        motor_rate: Default::default(),
    };
    let mut est_state = estimator.initial_state(Pose::lift(ep.estimator_start_pose()));
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut acc = MetricsAccumulator::default();
    let n = ep.n_ticks();
    let np = req.params.len();
    let (mut poses, mut poses_jac) = (Vec::new(), Vec::new());
    let (mut estimates, mut estimates_jac) = (Vec::new(), Vec::new());
    let jac = |p: &Pose<Dual<N>>| -> Vec<[f64; 3]> {
        (0..np)
            .map(|i| [p.x.eps[i], p.y.eps[i], p.theta.eps[i]])
            .collect()
    };
    let reference = ep.reference();
    let mut seen = Seen::initial(est_state.pose);
    for k in 0..n {
        let (_, t) = tick(
            &models,
            &ep,
            &mut state,
            &mut est_state,
            &mut seen,
            k,
            None,
            |seen| law.command(seen, reference, k),
            &mut rng,
        );
        acc.add(&t.error, &t.error_legacy, t.collided);
        if req.trajectories {
            let p = state.pose;
            poses.push(p.re());
            poses_jac.push(jac(&p));
            estimates.push(seen.estimate.re());
            estimates_jac.push(jac(&seen.estimate));
        }
    }
    let m = acc.finish(&state.pose, ep.goal());
    let vals = [
        m.tracking_cost,
        m.rms_pos,
        m.rms_heading,
        m.final_error,
        m.tracking_cost_legacy,
    ];
    Ok(EpisodeSensitivity {
        metrics: vals.map(|v| v.re),
        metrics_jac: (0..np).map(|i| vals.map(|v| v.eps[i])).collect(),
        poses,
        poses_jac,
        estimates,
        estimates_jac,
        collided: m.collided,
    })
}

/// Values and exact Jacobians of every seed's episode (in parallel over seeds).
pub fn sensitivities(
    problem: &Arc<Problem>,
    req: &SensitivityRequest,
    seeds: &[u64],
) -> Result<Vec<EpisodeSensitivity>, ConfigError> {
    req.check()?;
    // A law the dual-number runs cannot differentiate is refused before any work.
    problem.law().check_differentiable()?;
    if seeds.len() > MAX_SEEDS {
        return Err(ConfigError::new(
            "seeds",
            format!(
                "{} seeds is more than one call takes ({MAX_SEEDS})",
                seeds.len()
            ),
        ));
    }
    // Randomized episodes have their own lengths: size the work by the longest (and refuse
    // a seed whose task cannot be drawn, naming it; the runs below then draw the same tasks).
    let longest = if problem.is_randomized() {
        let mut longest = 0;
        for (i, &s) in seeds.iter().enumerate() {
            let ep = problem
                .try_episode(s)
                .map_err(|e| ConfigError::new(format!("seeds[{i}]"), e.to_string()))?;
            longest = longest.max(ep.n_ticks());
        }
        longest
    } else {
        problem.n_ticks()
    };
    let work = seeds.len().saturating_mul(longest);
    if work > MAX_WORK {
        return Err(ConfigError::new(
            "seeds",
            format!(
                "{} seeds x {} ticks is more than one call computes ({MAX_WORK})",
                seeds.len(),
                longest
            ),
        ));
    }
    let p = req.params.len();
    let values = work.saturating_mul(3 * p);
    if req.trajectories && values > MAX_TRAJECTORY_VALUES {
        return Err(ConfigError::new(
            "trajectories",
            format!(
                "{} seeds x {} ticks x 3 x {p} parameters is more than one call returns ({MAX_TRAJECTORY_VALUES}); ask for fewer seeds or no trajectories",
                seeds.len(),
                longest
            ),
        ));
    }
    // A damping ratio only a second-order motor has (the schema's `None` is first order).
    if req.params.contains(&Param::MotorDamping) && problem.config().robot.motor_damping.is_none() {
        return Err(ConfigError::new(
            "params",
            "robot.motor_damping: the problem's motor is first order (no robot.motor_damping), which has no damping ratio to differentiate by; give the problem one",
        ));
    }
    macro_rules! dispatch {
        ($($n:literal),*) => {
            match SUPPORTED_SIZES.iter().find(|&&s| s >= p) {
                $(Some($n) => seeds.par_iter().map(|&s| episode::<$n>(problem, req, s)).collect(),)*
                _ => unreachable!("checked: 1 <= P <= 20"),
            }
        };
    }
    dispatch!(1, 2, 3, 4, 6, 8, 10, 12, 16, 20)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problem() -> Arc<Problem> {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/diffsim_env/problems/empty.yaml"
        );
        Arc::new(Problem::from_path(path).unwrap())
    }

    #[test]
    fn values_are_the_plain_simulation_bit_for_bit() {
        let p = problem();
        let req = SensitivityRequest {
            params: vec![Param::Kx, Param::WheelRadius, Param::SlipR],
            gains: None,
            trajectories: true,
        };
        let out = sensitivities(&p, &req, &[3, 4]).unwrap();
        for (o, seed) in out.iter().zip([3, 4]) {
            let (log, m) = crate::sim::simulate(p.clone(), seed).unwrap();
            assert_eq!(
                o.metrics,
                [
                    m.tracking_cost,
                    m.rms_pos,
                    m.rms_heading,
                    m.final_error,
                    m.tracking_cost_legacy
                ]
            );
            assert_eq!(o.poses.len(), log.len());
            assert!(o.poses.iter().zip(&log).all(|(a, r)| *a == r.pose));
            assert!(o.estimates.iter().zip(&log).all(|(a, r)| *a == r.est));
        }
    }

    #[test]
    fn bad_requests_name_the_argument() {
        let p = problem();
        let mut req = SensitivityRequest {
            params: vec![],
            gains: None,
            trajectories: false,
        };
        assert_eq!(sensitivities(&p, &req, &[0]).unwrap_err().field, "params");
        req.params = vec![Param::Kx, Param::Kx];
        assert!(sensitivities(&p, &req, &[0])
            .unwrap_err()
            .to_string()
            .contains("kx is named twice"));
        assert!(Param::parse("robot.wheel_radiu").is_err());
        assert_eq!(Param::parse("controller.gains.ky").unwrap(), Param::Ky);
    }
}

//! A validated, planned problem: the configuration plus everything derived from it once
//! (reference samples, world, subsystem parameters), shared by every `Sim` that runs it.

use std::io::Read;
use std::path::Path;
use std::sync::Arc;

use crate::config::{parse_yaml, EstimatorKind, Gains, ProblemConfig, Waypoint};
use crate::control::{ControlLaw, KnobSetting, Knobs};
use crate::error::ConfigError;
use crate::limits::{num, positive, up_to, MAX_NOISE, MAX_REFERENCE_MAGNITUDE};
use crate::math::{Pose, Wheels};
use crate::model::estimator::Estimator;
use crate::model::planner::Reference;
use crate::model::robot::{wheel_speeds, Robot};
use crate::model::sensors::Sensors;
use crate::model::world::World;
use crate::model::Models;
use crate::randomize::DrawStats;

/// The knobs [`Problem::knobs`] adds after the law's with `filter`: the standard deviations
/// of the process noise the estimator's filter assumes (`estimator.proc_pos_std`,
/// `estimator.proc_theta_std`).
pub const FILTER_KNOB_NAMES: [&str; 2] = ["proc_pos_std", "proc_theta_std"];

/// A problem ready to simulate. Immutable; share it with `Arc`.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    config: ProblemConfig,
    n_ticks: usize,
    reference: Reference,
    world: World,
    pub(crate) law: ControlLaw,
    pub(crate) robot: Robot,
    pub(crate) estimator: Estimator,
    pub(crate) sensors: Sensors,
}

impl Problem {
    /// Validate `config` and plan its reference. A randomized problem also draws the task of
    /// seed 0, so that a randomization that cannot draw a task is refused here.
    pub fn new(config: ProblemConfig) -> Result<Self, ConfigError> {
        let problem = Self::plan(config)?;
        if problem.config.randomize.is_some() {
            problem
                .draw_episode(0, &mut DrawStats::default())
                .map_err(|e| ConfigError {
                    message: format!("{} (checked when the problem is loaded)", e.message),
                    ..e
                })?;
        }
        Ok(problem)
    }

    fn plan(config: ProblemConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        let mut points = Vec::with_capacity(config.planner.waypoints.len() + 2);
        points.push(config.start);
        points.extend_from_slice(&config.planner.waypoints);
        points.push(config.goal);
        let reference = Reference::plan(&points, config.planner.time, config.time_step)
            .map_err(|e| ConfigError::new("planner", e.to_string()))?;
        Self::assemble(config, reference)
    }

    /// Validate `config` and take `reference` as its plan (the caller planned exactly
    /// `config`'s start, waypoints, goal and time: a randomized track, see
    /// [`crate::randomize`]).
    pub(crate) fn with_reference(
        config: ProblemConfig,
        reference: Reference,
    ) -> Result<Self, ConfigError> {
        config.validate()?;
        Self::assemble(config, reference)
    }

    fn assemble(config: ProblemConfig, reference: Reference) -> Result<Self, ConfigError> {
        if reference.samples().iter().any(|s| {
            ![s.x, s.y, s.theta, s.v, s.omega, s.ax, s.ay]
                .iter()
                .all(|v| v.is_finite())
        }) {
            return Err(ConfigError::new(
                "planner",
                "the reference is not finite (waypoints too far apart for the time scaling?)",
            ));
        }
        // Positions are bounded by the waypoints; speeds, turn rates and accelerations are not
        // (a cusp): refuse a plan no robot could follow, before it reaches an observation.
        if let Some((i, s)) = reference.samples().iter().enumerate().find(|(_, s)| {
            ![s.v, s.omega, s.ax, s.ay, s.theta]
                .iter()
                .all(|v| v.abs() <= MAX_REFERENCE_MAGNITUDE)
        }) {
            return Err(ConfigError::new(
                "planner",
                format!(
                    "the reference needs speed {} m/s, turn rate {} rad/s, acceleration ({}, {}) \
                     m/s^2 at t = {} s (more than {} in magnitude: a cusp, or waypoints too far \
                     apart for planner.time)",
                    num(s.v),
                    num(s.omega),
                    num(s.ax),
                    num(s.ay),
                    i as f64 * config.time_step,
                    num(MAX_REFERENCE_MAGNITUDE)
                ),
            ));
        }
        Ok(Self {
            world: World::from_config(&config.environment),
            law: ControlLaw::from_config(&config),
            robot: Robot::from_config(&config),
            estimator: Estimator::from_config(&config),
            sensors: Sensors::from_config(&config),
            reference,
            n_ticks: config.n_ticks(),
            config,
        })
    }

    /// Parse, validate and plan a YAML (or JSON) document.
    pub fn from_yaml_str(text: &str) -> Result<Self, ConfigError> {
        Self::new(parse_yaml(text)?)
    }

    /// Read a problem file.
    pub fn from_path(path: impl AsRef<Path>) -> Result<Self, ConfigError> {
        let path = path.as_ref();
        let too_large = |len: u64| {
            ConfigError::new(
                "(document)",
                format!(
                    "{} is {len} bytes, larger than a problem may be ({} bytes)",
                    path.display(),
                    crate::limits::MAX_DOCUMENT_BYTES
                ),
            )
        };
        if let Ok(meta) = std::fs::metadata(path) {
            if meta.len() > crate::limits::MAX_DOCUMENT_BYTES as u64 {
                return Err(too_large(meta.len()));
            }
        }
        let cannot = |e: std::io::Error| {
            ConfigError::new("(document)", format!("cannot read {}: {e}", path.display()))
        };
        // Read at most one byte more than a problem may have: a device or a pipe that never
        // ends is an error, not a hang.
        let mut bytes = Vec::new();
        std::fs::File::open(path)
            .and_then(|f| {
                f.take(crate::limits::MAX_DOCUMENT_BYTES as u64 + 1)
                    .read_to_end(&mut bytes)
            })
            .map_err(cannot)?;
        if bytes.len() > crate::limits::MAX_DOCUMENT_BYTES {
            return Err(too_large(bytes.len() as u64));
        }
        let text = String::from_utf8(bytes).map_err(|_| {
            ConfigError::new(
                "(document)",
                format!("cannot read {}: not UTF-8 text", path.display()),
            )
        })?;
        Self::from_yaml_str(&text)
    }

    /// The problem of the episode with `seed`: this one, or, with a `randomize:` section, the
    /// task drawn for that seed ([`crate::randomize`]), or an error if none could be drawn.
    pub fn try_episode(self: &Arc<Self>, seed: u64) -> Result<Arc<Problem>, ConfigError> {
        match &self.config.randomize {
            None => Ok(self.clone()),
            Some(_) => self
                .draw_episode(seed, &mut DrawStats::default())
                .map(Arc::new),
        }
    }

    /// The randomized task of `seed`, planned (counting its redrawn tracks in `stats`).
    fn draw_episode(&self, seed: u64, stats: &mut DrawStats) -> Result<Problem, ConfigError> {
        let rz = self
            .config
            .randomize
            .as_ref()
            .expect("a randomized problem");
        let drawn = rz.draw(&self.config, seed, stats)?;
        match drawn.reference {
            Some(reference) => Self::with_reference(drawn.config, reference),
            None => Self::new(drawn.config),
        }
    }

    /// How often tracks are redrawn, over the episodes of `seeds` (see [`DrawStats`]); `None`
    /// unless the problem is randomized.
    pub fn draw_stats(&self, seeds: impl IntoIterator<Item = u64>) -> Option<DrawStats> {
        self.config.randomize.as_ref()?;
        let mut stats = DrawStats::default();
        for seed in seeds {
            stats.episodes += 1;
            if self.draw_episode(seed, &mut stats).is_err() {
                stats.failed += 1;
            }
        }
        Some(stats)
    }

    /// [`Problem::try_episode`] for callers that cannot fail (a simulation's reset): a seed whose
    /// task cannot be drawn gives the problem itself. Every public entry point that resets a
    /// simulation checks for that with `sim::check_episode` and raises instead.
    pub fn episode(self: &Arc<Self>, seed: u64) -> Arc<Problem> {
        self.try_episode(seed).unwrap_or_else(|_| self.clone())
    }

    /// The models one tick runs ([`crate::sim::tick`]): the robot, its sensors, the
    /// estimator.
    pub fn models(&self) -> Models<'_> {
        Models {
            robot: &self.robot,
            sensors: &self.sensors,
            estimator: &self.estimator,
        }
    }

    /// Whether episodes draw their own task ([`Problem::episode`]).
    pub fn is_randomized(&self) -> bool {
        self.config.randomize.is_some()
    }

    /// The same problem with other controller gains (no replanning).
    pub fn with_gains(&self, gains: Gains) -> Result<Self, ConfigError> {
        gains.validate("gains")?;
        let mut p = self.clone();
        p.config.controller.gains = gains;
        Ok(p)
    }

    /// The same problem with other MPC weights `[position, heading, effort, rate]` (no
    /// replanning): [`Problem::with_knobs`] of an MPC problem, a convenience; an error unless
    /// its controller is MPC. Errors name `mpc_weights`.
    pub fn with_mpc_weights(&self, weights: &[f64]) -> Result<Self, ConfigError> {
        if self.law.mpc().is_none() {
            return Err(ConfigError::new(
                "mpc_weights",
                "the problem's controller is not MPC (controller.type: mpc)",
            ));
        }
        self.with_knobs(weights, "mpc_weights")
    }

    /// The same problem with other values of its law's knobs ([`ControlLaw::knobs`]: the
    /// gains, or MPC's weights), no replanning; errors name `arg`.
    pub fn with_knobs(&self, values: &[f64], arg: &str) -> Result<Self, ConfigError> {
        self.with_tuned(values, arg, false)
    }

    /// What tuning may change: the law's knobs ([`ControlLaw::knobs`]) and, with `filter`,
    /// after them the process noise the estimator's filter assumes ([`FILTER_KNOB_NAMES`]);
    /// an error naming `filter` for a problem without a filter (dead reckoning).
    pub fn knobs(&self, filter: bool) -> Result<Knobs, ConfigError> {
        let mut k = self.law.knobs(&self.config);
        if filter {
            self.check_filter()?;
            let e = &self.config.estimator;
            k.names.extend(FILTER_KNOB_NAMES);
            k.values.extend([e.proc_pos_std, e.proc_theta_std]);
        }
        Ok(k)
    }

    /// These values of [`Problem::knobs`] (with `filter` or not), validated, as what they
    /// change ([`KnobSetting`]: the filter's knobs live in the problem's configuration);
    /// errors name `arg[i]` / `arg.name`.
    pub fn apply_knobs(
        &self,
        values: &[f64],
        arg: &str,
        filter: bool,
    ) -> Result<KnobSetting, ConfigError> {
        if !filter {
            return self.law.apply_knobs(&self.config, values, arg);
        }
        let names = self.knobs(true)?.names;
        if values.len() != names.len() {
            return Err(ConfigError::new(
                arg,
                format!(
                    "needs {} values ({}), got {}",
                    names.len(),
                    names.join(", "),
                    values.len()
                ),
            ));
        }
        let (law, noise) = values.split_at(values.len() - FILTER_KNOB_NAMES.len());
        let mut config = self.law.with_knobs(&self.config, law, arg)?;
        for (name, v) in FILTER_KNOB_NAMES.iter().zip(noise) {
            let field = format!("{arg}.{name}");
            positive(&field, *v)?;
            up_to(&field, *v, MAX_NOISE, "")?;
        }
        config.estimator.proc_pos_std = noise[0];
        config.estimator.proc_theta_std = noise[1];
        Ok(KnobSetting::Config(Box::new(config)))
    }

    /// The same problem with these values of [`Problem::knobs`] (with `filter` or not), no
    /// replanning; errors name `arg`.
    pub fn with_tuned(&self, values: &[f64], arg: &str, filter: bool) -> Result<Self, ConfigError> {
        Ok(match self.apply_knobs(values, arg, filter)? {
            KnobSetting::Gains(gains) => {
                let mut config = self.config.clone();
                config.controller.gains = gains;
                self.with_knob_config(config)
            }
            KnobSetting::Config(config) => self.with_knob_config(*config),
        })
    }

    fn check_filter(&self) -> Result<(), ConfigError> {
        match self.config.estimator.kind {
            EstimatorKind::Kf => Ok(()),
            EstimatorKind::Dr => Err(ConfigError::new(
                "filter",
                "the problem's estimator is dead reckoning (estimator.type: dr): it has no \
                 filter whose process noise could be tuned",
            )),
        }
    }

    /// The same problem with `config`, which differs from its own only in what
    /// [`Problem::apply_knobs`] changes and validated: the control law's settings and the
    /// filter's process noise (no replanning; the law and the estimator are rebuilt).
    pub(crate) fn with_knob_config(&self, config: ProblemConfig) -> Self {
        let mut p = self.clone();
        p.law = ControlLaw::from_config(&config);
        p.estimator = Estimator::from_config(&config);
        p.config = config;
        p
    }

    /// About the bytes a copy of this problem takes (its reference, world, waypoints and
    /// obstacles).
    pub(crate) fn approx_bytes(&self) -> usize {
        std::mem::size_of::<Self>()
            + std::mem::size_of_val(self.reference.samples())
            + std::mem::size_of_val(self.world.obstacles.as_slice())
            + 2 * std::mem::size_of_val(self.config.planner.waypoints.as_slice())
            + std::mem::size_of_val(self.config.environment.obstacles.as_slice())
    }

    /// The control law.
    pub fn law(&self) -> &ControlLaw {
        &self.law
    }

    pub fn config(&self) -> &ProblemConfig {
        &self.config
    }
    pub fn reference(&self) -> &Reference {
        &self.reference
    }
    pub fn world(&self) -> &World {
        &self.world
    }
    pub fn gains(&self) -> Gains {
        self.config.controller.gains
    }
    pub fn dt(&self) -> f64 {
        self.config.time_step
    }
    /// Ticks in an episode: `round(sim_time / dt) + 1`.
    #[inline]
    pub fn n_ticks(&self) -> usize {
        self.n_ticks
    }
    pub fn start_pose(&self) -> Pose {
        pose(self.config.start)
    }
    pub fn estimator_start_pose(&self) -> Pose {
        pose(self.config.estimator_start())
    }
    pub fn goal(&self) -> (f64, f64) {
        (self.config.goal.x, self.config.goal.y)
    }
    /// The robot's collision radius, `base_diameter / 2`.
    pub fn robot_radius(&self) -> f64 {
        0.5 * self.config.robot.base_diameter
    }
    /// The wheel speeds each reference sample needs of the true robot (its own wheel radius
    /// and base diameter), rad/s.
    pub fn reference_wheel_speeds(&self) -> Vec<Wheels> {
        let r = &self.config.robot;
        let (inv_r, l) = (1.0 / r.wheel_radius, r.base_diameter);
        self.reference
            .samples()
            .iter()
            .map(|s| wheel_speeds(s.v, s.omega, inv_r, l))
            .collect()
    }

    /// MPC, when the problem's controller is MPC.
    pub fn mpc(&self) -> Option<&crate::control::mpc::Mpc> {
        self.law.mpc()
    }
}

/// What a problem's reference asks of its robot, against what the robot can do.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Feasibility {
    /// Peak reference speed (m/s).
    pub ref_speed: f64,
    /// The robot's top straight-line speed `r u_max` (m/s).
    pub robot_speed: f64,
    /// Peak wheel speed the reference needs, `max |(v +- omega L / 2) / r|` (rad/s).
    pub ref_wheel_speed: f64,
    /// `max_wheel_speed` (rad/s).
    pub max_wheel_speed: f64,
    /// The largest heading change between two consecutive reference samples (rad) and the
    /// time of the later one (s).
    pub heading_step: f64,
    pub heading_step_time: f64,
    /// The most the robot can turn in one tick, `2 r u_max / L dt` (rad).
    pub heading_step_limit: f64,
}

impl Feasibility {
    /// The wheels cannot reach the speeds the reference needs.
    pub fn too_fast(&self) -> bool {
        self.ref_wheel_speed > self.max_wheel_speed * 1.0001
    }
    /// The reference turns faster between two samples than the robot can in a tick (a cusp:
    /// it reverses, or turns in place faster than the wheels allow).
    pub fn turns_too_fast(&self) -> bool {
        self.heading_step > self.heading_step_limit
    }
}

impl Problem {
    /// What the reference asks of the robot (the true robot of this problem).
    pub fn feasibility(&self) -> Feasibility {
        let r = &self.config.robot;
        let s = self.reference.samples();
        let (step, at) = self.reference.max_heading_step();
        Feasibility {
            ref_speed: s.iter().map(|s| s.v.abs()).fold(0.0, f64::max),
            robot_speed: r.wheel_radius * r.max_wheel_speed,
            ref_wheel_speed: self
                .reference_wheel_speeds()
                .iter()
                .map(|w| w.r.abs().max(w.l.abs()))
                .fold(0.0, f64::max),
            max_wheel_speed: r.max_wheel_speed,
            heading_step: step,
            heading_step_time: at as f64 * self.dt(),
            heading_step_limit: r.max_turn_rate() * self.dt(),
        }
    }
}

fn pose(w: Waypoint) -> Pose {
    Pose::new(w.x, w.y, w.heading.unwrap_or(0.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rl::env::{ActionKind, Env, EnvSpec};
    use crate::sim::{check_episode, Sim};

    fn random_tracks(speed: f64) -> ProblemConfig {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/diffsim_env/problems/random_tracks.yaml"
        );
        let mut cfg = parse_yaml(&std::fs::read_to_string(path).unwrap()).unwrap();
        cfg.randomize
            .as_mut()
            .unwrap()
            .track
            .as_mut()
            .unwrap()
            .speed = speed;
        cfg
    }

    #[test]
    fn a_task_that_cannot_be_drawn_is_an_error_at_load_time_and_at_reset() {
        let e = Problem::new(random_tracks(1e-9)).unwrap_err();
        assert_eq!(e.field, "randomize.track", "{e}");
        assert!(
            e.message.contains("seed 0") && e.message.contains("loaded"),
            "{e}"
        );
        // Past the load-time check (as a seed other than 0 could be): every reset says so.
        let p = Arc::new(Problem::plan(random_tracks(1e-9)).unwrap());
        assert!(p.try_episode(5).is_err());
        let sim = Sim::new(p.clone(), 5);
        let e = check_episode(&sim).unwrap_err();
        assert!(e.message.contains("seed 5"), "{e}");
        let spec = Arc::new(EnvSpec::new(ActionKind::Wheels, &p));
        let mut env = Env::new(p.clone(), spec, 0).unwrap();
        let mut obs = vec![1.0; env.spec().obs_dim()];
        let e = env.reset(7, &mut obs).unwrap_err();
        assert_eq!(e.arg, "randomize.track");
        assert!(env.is_over() && obs.iter().all(|v| *v == 0.0));
        // A drawable randomization passes both checks.
        let ok = Arc::new(Problem::new(random_tracks(0.6)).unwrap());
        check_episode(&Sim::new(ok.clone(), 5)).unwrap();
        assert!(!Arc::ptr_eq(&ok.episode(5), &ok));
    }

    #[test]
    fn a_cusp_in_the_plan_is_refused() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/diffsim_env/problems/empty.yaml"
        );
        let mut cfg = parse_yaml(&std::fs::read_to_string(path).unwrap()).unwrap();
        // There and back through a repeated waypoint in three ticks of 0.1 ms: about 6e8 m/s^2.
        cfg.start = Waypoint::with_heading(0.0, 0.0, 0.0);
        cfg.goal = Waypoint::new(0.0, 0.0);
        cfg.planner.waypoints = vec![Waypoint::new(1.0, 0.0), Waypoint::new(1.0, 0.0)];
        cfg.time_step = 1e-4;
        cfg.planner.time = 3e-4;
        cfg.sim_time = 1.0;
        let e = Problem::new(cfg.clone()).unwrap_err();
        assert_eq!(e.field, "planner", "{e}");
        assert!(e.message.contains("more than 1e8"), "{e}");
        // The same path over a second is fine.
        cfg.planner.time = 1.0;
        Problem::new(cfg).unwrap();
    }
}

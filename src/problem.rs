//! A validated, planned problem: the configuration plus everything derived from it once
//! (reference samples, world, subsystem parameters), shared by every `Sim` that runs it.

use std::path::Path;
use std::sync::Arc;

use crate::config::{parse_yaml, ConfigError, Gains, ProblemConfig, Waypoint};
use crate::controller::Controller;
use crate::estimator::Estimator;
use crate::math::Pose;
use crate::planner::Reference;
use crate::robot::Robot;
use crate::world::World;

/// A problem ready to simulate. Immutable; share it with `Arc`.
#[derive(Debug, Clone, PartialEq)]
pub struct Problem {
    config: ProblemConfig,
    n_ticks: usize,
    reference: Reference,
    world: World,
    pub(crate) controller: Controller,
    pub(crate) robot: Robot,
    pub(crate) estimator: Estimator,
}

impl Problem {
    /// Validate `config` and plan its reference.
    pub fn new(config: ProblemConfig) -> Result<Self, ConfigError> {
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
        Ok(Self {
            world: World::from_config(&config.environment),
            controller: Controller::from_config(&config),
            robot: Robot::from_config(&config),
            estimator: Estimator::from_config(&config),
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
        let text = std::fs::read_to_string(path).map_err(|e| {
            ConfigError::new("(document)", format!("cannot read {}: {e}", path.display()))
        })?;
        Self::from_yaml_str(&text)
    }

    /// The problem of the episode with `seed`: this one, or, with a `randomize:` section, the
    /// task drawn for that seed ([`crate::randomize`]).
    pub fn episode(self: &Arc<Self>, seed: u64) -> Arc<Problem> {
        match &self.config.randomize {
            None => self.clone(),
            // The ranges are validated, so a drawn task is always valid; keep the problem
            // itself if that ever failed rather than stop an episode.
            Some(rz) => rz
                .episode(self, seed)
                .map(Arc::new)
                .unwrap_or_else(|_| self.clone()),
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
}

fn pose(w: Waypoint) -> Pose {
    Pose::new(w.x, w.y, w.heading.unwrap_or(0.0))
}

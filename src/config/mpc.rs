//! The `controller.mpc:` section of the schema: MPC's horizon, weights and solver settings
//! (the law itself is `control::mpc`).

use serde::{Deserialize, Serialize};

use crate::error::ConfigError;
use crate::limits::{in_range, positive, up_to, MAX_TIME_CONSTANT};

/// Longest horizon, in ticks.
pub const MAX_HORIZON: usize = 200;
/// Most iterations per tick.
pub const MAX_ITERATIONS: usize = 1000;
/// Largest weight.
pub const MAX_WEIGHT: f64 = 1e9;

fn default_horizon() -> usize {
    20
}
fn default_position() -> f64 {
    1.0
}
fn default_heading() -> f64 {
    1.0
}
fn default_effort() -> f64 {
    1e-3
}
fn default_rate() -> f64 {
    1e-3
}
fn default_max_iterations() -> usize {
    10
}
fn default_tolerance() -> f64 {
    1e-4
}

/// The `controller.mpc:` section.
///
/// ```yaml
/// controller:
///   type: mpc
///   gains: [5, 5, 3, 0.4, 0.4, 0.2, 0.2]   # the geometric law, for the fallback
///   mpc:                     # every field optional
///     horizon: 20            # ticks, 1 to 200
///     position: 1.0          # weight on |p - r|^2 (1/m^2)
///     heading: 1.0           # weight on the heading error^2 (1/rad^2)
///     effort: 0.001          # weight on ((c - c*) / u_max)^2
///     rate: 0.001            # weight on ((c_j - c_{j-1}) / u_max)^2
///     time_constant: 0.05    # s, the model's motor lag (default: robot.time_constant)
///     max_iterations: 10     # box-DDP iterations per tick, 1 to 1000
///     tolerance: 0.0001      # converged when no command moves by more than this x u_max
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MpcConfig {
    #[serde(default = "default_horizon")]
    pub horizon: usize,
    #[serde(default = "default_position")]
    pub position: f64,
    #[serde(default = "default_heading")]
    pub heading: f64,
    #[serde(default = "default_effort")]
    pub effort: f64,
    #[serde(default = "default_rate")]
    pub rate: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_constant: Option<f64>,
    #[serde(default = "default_max_iterations")]
    pub max_iterations: usize,
    #[serde(default = "default_tolerance")]
    pub tolerance: f64,
}

impl Default for MpcConfig {
    fn default() -> Self {
        Self {
            horizon: default_horizon(),
            position: default_position(),
            heading: default_heading(),
            effort: default_effort(),
            rate: default_rate(),
            time_constant: None,
            max_iterations: default_max_iterations(),
            tolerance: default_tolerance(),
        }
    }
}

/// Names of the weights, in the order of [`MpcConfig::weights`].
pub const WEIGHT_NAMES: [&str; 4] = ["position", "heading", "effort", "rate"];

impl MpcConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        let f = |name: &str| format!("controller.mpc.{name}");
        if !(1..=MAX_HORIZON).contains(&self.horizon) {
            return Err(ConfigError::new(
                f("horizon"),
                format!("must be in [1, {MAX_HORIZON}] ticks, got {}", self.horizon),
            ));
        }
        if !(1..=MAX_ITERATIONS).contains(&self.max_iterations) {
            return Err(ConfigError::new(
                f("max_iterations"),
                format!(
                    "must be in [1, {MAX_ITERATIONS}], got {}",
                    self.max_iterations
                ),
            ));
        }
        for (name, w) in WEIGHT_NAMES.iter().zip(self.weights()) {
            up_to(&f(name), w, MAX_WEIGHT, "")?;
        }
        if self.position + self.heading <= 0.0 {
            return Err(ConfigError::new(
                f("position"),
                "position and heading weights are both 0: nothing to track",
            ));
        }
        if self.effort + self.rate <= 0.0 {
            return Err(ConfigError::new(
                f("effort"),
                "effort and rate weights are both 0: the QP would be singular where no \
                 command moves the pose within the horizon (give either a weight > 0)",
            ));
        }
        if let Some(tau) = self.time_constant {
            up_to(&f("time_constant"), tau, MAX_TIME_CONSTANT, "s")?;
        }
        positive(&f("tolerance"), self.tolerance)?;
        in_range(&f("tolerance"), self.tolerance, (0.0, 1.0), "")?;
        Ok(())
    }

    /// `[position, heading, effort, rate]`.
    pub fn weights(&self) -> [f64; 4] {
        [self.position, self.heading, self.effort, self.rate]
    }

    /// These weights instead (validated by the caller).
    pub fn with_weights(mut self, w: [f64; 4]) -> Self {
        [self.position, self.heading, self.effort, self.rate] = w;
        self
    }
}

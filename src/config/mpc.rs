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
fn one() -> usize {
    1
}
fn is_one(v: &usize) -> bool {
    *v == 1
}
fn is_default<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
}

/// What MPC's command drives (`controller.mpc.inner`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Inner {
    /// The wheels directly (MPC's command is the wheel command).
    #[default]
    None,
    /// The geometric law's wheel PI loops, with `controller.gains`' `kp_r, kp_l, ki_r, ki_l`:
    /// MPC's command is their wheel-speed reference `u*`, tracked on the encoders every tick.
    Pi,
}

/// MPC's terminal cost (`controller.mpc.terminal`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Terminal {
    /// The stage's state cost at the last step.
    #[default]
    None,
    /// `z' P z` with `P` from the discrete Riccati equation of the linearization at the
    /// horizon's end.
    Riccati,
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
///     # the variants (the defaults are plain MPC):
///     inner: none            # none | pi: MPC's command is the wheel PI loops' reference
///     resolve_every: 1       # ticks between solves, 1 to horizon (between: the plan's next)
///     along: 2.0             # weight on the along-track error^2; position then weighs the
///                            # lateral error only (default: none, the isotropic position)
///     terminal: none         # none | riccati: terminal cost from the discrete Riccati eq.
///     block: 1               # ticks a command is held (move-blocking), divides horizon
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
    #[serde(default, skip_serializing_if = "is_default")]
    pub inner: Inner,
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub resolve_every: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub along: Option<f64>,
    #[serde(default, skip_serializing_if = "is_default")]
    pub terminal: Terminal,
    #[serde(default = "one", skip_serializing_if = "is_one")]
    pub block: usize,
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
            inner: Inner::None,
            resolve_every: 1,
            along: None,
            terminal: Terminal::None,
            block: 1,
        }
    }
}

/// Names of the weights, in the order of [`MpcConfig::weights`].
pub const WEIGHT_NAMES: [&str; 4] = ["position", "heading", "effort", "rate"];
/// Names of the weights with the error in the path frame (`along` given).
pub const PATH_WEIGHT_NAMES: [&str; 5] = ["position", "along", "heading", "effort", "rate"];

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
        if let Some(a) = self.along {
            up_to(&f("along"), a, MAX_WEIGHT, "")?;
        }
        if self.position + self.heading + self.along.unwrap_or(0.0) <= 0.0 {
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
        if !(1..=self.horizon).contains(&self.resolve_every) {
            return Err(ConfigError::new(
                f("resolve_every"),
                format!(
                    "must be in [1, horizon = {}] ticks (a plan lasts its horizon), got {}",
                    self.horizon, self.resolve_every
                ),
            ));
        }
        if self.block == 0 || !self.horizon.is_multiple_of(self.block) {
            return Err(ConfigError::new(
                f("block"),
                format!(
                    "must divide the horizon ({} ticks) into whole blocks, got {}",
                    self.horizon, self.block
                ),
            ));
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

    /// The names of the weights tuning may change, in the order of [`MpcConfig::knob_weights`]:
    /// [`WEIGHT_NAMES`], with `along` after `position` when it is given.
    pub fn weight_names(&self) -> &'static [&'static str] {
        if self.along.is_some() {
            &PATH_WEIGHT_NAMES
        } else {
            &WEIGHT_NAMES
        }
    }

    /// The values of [`MpcConfig::weight_names`].
    pub fn knob_weights(&self) -> Vec<f64> {
        match self.along {
            Some(a) => vec![self.position, a, self.heading, self.effort, self.rate],
            None => self.weights().to_vec(),
        }
    }

    /// These values of [`MpcConfig::weight_names`] instead (their count checked and their
    /// values validated by the caller).
    pub fn with_knob_weights(mut self, w: &[f64]) -> Self {
        if self.along.is_some() {
            self.along = Some(w[1]);
            self.with_weights([w[0], w[2], w[3], w[4]])
        } else {
            self.with_weights([w[0], w[1], w[2], w[3]])
        }
    }
}

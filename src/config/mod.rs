//! The YAML problem schema: one definition, used by Rust, by Python (dicts go through the
//! same serde types) and by everything written back out (tuned problems, run summaries).
//!
//! ```yaml
//! sim_time: 5.0            # s, in (0, 1e6]
//! time_step: 0.01          # s, in [1e-4, 1] and <= sim_time
//! environment:
//!   min: [-5, -5]          # lower-left corner of the bounds
//!   max: [5, 5]            # upper-right corner
//!   obstacles:             # optional, default []
//!     - {center: [1.0, 1.0], size: [0.2, 0.4]}          # axis-aligned box ([x, y, z] / [sx, sy, sz] also accepted)
//!     - {center: [0.5, -0.5], radius: 0.1}              # circle
//! start: [0.0, 0.0, 0.0]   # x, y[, heading]
//! goal:  [2.0, 1.0, 1.57]  # x, y[, heading]
//! planner:
//!   waypoints: [[0.5, 0.0, -1.57], [1.0, 0.5]]          # each x, y[, heading]
//!   time: 4.0              # s, duration of the S-curve time scaling
//! controller:
//!   type: geometric        # optional: geometric (default) or mpc
//!   gains: [5.0, 5.0, 3.0, 0.4, 0.4, 0.2, 0.2]          # kx, ky, ktheta, kp_r, kp_l, ki_r, ki_l
//!   mpc: {horizon: 20}     # only with type: mpc (every field: crate::control::mpc::MpcConfig)
//! robot:
//!   type: differential_drive   # optional
//!   wheel_radius: 0.016        # m, > 0
//!   base_diameter: 0.089       # m, > 0 (distance between the wheels)
//!   max_wheel_speed: 40.0      # rad/s, > 0
//!   time_constant: 0.05        # s, >= 0 (first-order motor lag; < 1e-3 means none)
//!   slip_r: 0.4                # in [0, 1): eps ~ U[-slip, slip], wheel *= 1 - eps
//!   slip_l: 0.5
//!   delay_ticks: 0             # optional, integer in [0, 10]: a command reaches the motor this many ticks late
//!   motor_damping: 0.4         # optional, in [0.05, 5]: a second-order motor of this damping ratio, natural frequency 1 / time_constant rad/s
//! estimator:
//!   type: kf                   # kf (extended Kalman filter) or dr (dead reckoning)
//!   wheel_radius: 0.015        # the estimator's (and controller's) model of the robot
//!   base_diameter: 0.09
//!   noise_pos: 0.0001          # std of the position measurement, m
//!   noise_angle: 0.07          # std of the heading measurement, rad
//!   enc_angle_noise: 0.01      # std of each encoder's angle increment per tick, rad
//!   proc_pos_std: 0.7          # EKF process noise std on x and y per tick
//!   proc_theta_std: 0.7        # EKF process noise std on theta per tick
//!   start: [0.0, 0.0, 0.0]     # optional, default: the problem's start
//! sensors:                     # optional: the sensors' TRUE noise, when it is not what the
//!   noise_pos: 0.0003          # estimator assumes (each field optional; absent: the
//!   noise_angle: 0.1           # estimator's value, so one set of fields is both)
//!   enc_angle_noise: 0.02
//! ```
//!
//! Every number has a physical range, listed in [`crate::limits`] (positions within 10 km,
//! headings within 100 rad, gains in [0, 1e4], wheel radius in [1 mm, 10 m], ...): within them
//! every output of the simulation is finite.
//!
//! Every struct rejects unknown keys, so a typo is an error that names the key.
//! [`parse_yaml`] reports type errors with the dotted path of the field and the line;
//! [`ProblemConfig::validate`] reports values out of range, e.g.
//! `robot.time_constant: must be >= 0, got -0.1`.

pub use crate::error::ConfigError;
pub use mpc::MpcConfig;
use serde::{Deserialize, Serialize};

pub mod mpc;
pub mod randomize;

use randomize::RandomizeConfig;

use crate::limits::{
    check_document, in_range, magnitude, non_negative, positive, positive_in, up_to, BASE_DIAMETER,
    MAX_COORDINATE, MAX_DELAY_TICKS, MAX_DURATION, MAX_GAIN, MAX_HEADING, MAX_NOISE, MAX_OBSTACLES,
    MAX_TIME_CONSTANT, MAX_WHEEL_SPEED, MOTOR_DAMPING, TIME_STEP, WHEEL_RADIUS,
};

/// Most waypoints a planner problem may have (the KKT system is dense).
pub const MAX_WAYPOINTS: usize = 100;
/// Most ticks an episode may have (1e7: over a day at dt = 0.01 s).
pub const MAX_TICKS: usize = 10_000_000;
/// Most reference samples (`planner.time / time_step`) a problem may ask for (about 200 MB).
pub const MAX_REFERENCE_SAMPLES: usize = 2_000_000;

/// `x, y` and an optional heading: 2 or 3 numbers in YAML.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Vec<f64>", into = "Vec<f64>")]
pub struct Waypoint {
    pub x: f64,
    pub y: f64,
    /// Heading in rad; `None` leaves it free.
    pub heading: Option<f64>,
}

impl Waypoint {
    /// A waypoint without a heading.
    pub fn new(x: f64, y: f64) -> Self {
        Self {
            x,
            y,
            heading: None,
        }
    }
    /// A waypoint with a heading.
    pub fn with_heading(x: f64, y: f64, heading: f64) -> Self {
        Self {
            x,
            y,
            heading: Some(heading),
        }
    }
}

impl TryFrom<Vec<f64>> for Waypoint {
    type Error = String;
    fn try_from(v: Vec<f64>) -> Result<Self, String> {
        match v[..] {
            [x, y] => Ok(Self::new(x, y)),
            [x, y, h] => Ok(Self::with_heading(x, y, h)),
            _ => Err(format!(
                "expected 2 or 3 numbers [x, y] or [x, y, heading], got {}",
                v.len()
            )),
        }
    }
}

impl From<Waypoint> for Vec<f64> {
    fn from(w: Waypoint) -> Self {
        match w.heading {
            Some(h) => vec![w.x, w.y, h],
            None => vec![w.x, w.y],
        }
    }
}

/// Exactly two numbers `[x, y]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Vec<f64>", into = "Vec<f64>")]
pub struct Vec2 {
    pub x: f64,
    pub y: f64,
}

impl TryFrom<Vec<f64>> for Vec2 {
    type Error = String;
    fn try_from(v: Vec<f64>) -> Result<Self, String> {
        match v[..] {
            [x, y] => Ok(Self { x, y }),
            _ => Err(format!("expected 2 numbers [x, y], got {}", v.len())),
        }
    }
}

impl From<Vec2> for Vec<f64> {
    fn from(v: Vec2) -> Self {
        vec![v.x, v.y]
    }
}

/// Two or three numbers; the third (height, for drawing) is optional.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Vec<f64>", into = "Vec<f64>")]
pub struct Vec2or3 {
    pub x: f64,
    pub y: f64,
    pub z: Option<f64>,
}

impl TryFrom<Vec<f64>> for Vec2or3 {
    type Error = String;
    fn try_from(v: Vec<f64>) -> Result<Self, String> {
        match v[..] {
            [x, y] => Ok(Self { x, y, z: None }),
            [x, y, z] => Ok(Self { x, y, z: Some(z) }),
            _ => Err(format!("expected 2 or 3 numbers, got {}", v.len())),
        }
    }
}

impl From<Vec2or3> for Vec<f64> {
    fn from(v: Vec2or3) -> Self {
        match v.z {
            Some(z) => vec![v.x, v.y, z],
            None => vec![v.x, v.y],
        }
    }
}

/// The seven controller gains, in the order of the YAML list.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Vec<f64>", into = "Vec<f64>")]
pub struct Gains {
    pub kx: f64,
    pub ky: f64,
    pub ktheta: f64,
    pub kp_r: f64,
    pub kp_l: f64,
    pub ki_r: f64,
    pub ki_l: f64,
}

/// Names of the gains in list order.
pub const GAIN_NAMES: [&str; 7] = ["kx", "ky", "ktheta", "kp_r", "kp_l", "ki_r", "ki_l"];

impl Gains {
    /// Gains from `[kx, ky, ktheta, kp_r, kp_l, ki_r, ki_l]`.
    pub fn from_array(g: [f64; 7]) -> Self {
        Self {
            kx: g[0],
            ky: g[1],
            ktheta: g[2],
            kp_r: g[3],
            kp_l: g[4],
            ki_r: g[5],
            ki_l: g[6],
        }
    }
    /// `[kx, ky, ktheta, kp_r, kp_l, ki_r, ki_l]`.
    pub fn to_array(self) -> [f64; 7] {
        [
            self.kx,
            self.ky,
            self.ktheta,
            self.kp_r,
            self.kp_l,
            self.ki_r,
            self.ki_l,
        ]
    }
    /// Gains must be finite and in `[0, MAX_GAIN]`; `field` names them in the error.
    pub fn validate(&self, field: &str) -> Result<(), ConfigError> {
        for (name, g) in GAIN_NAMES.iter().zip(self.to_array()) {
            up_to(&format!("{field}.{name}"), g, MAX_GAIN, "")?;
        }
        Ok(())
    }
}

impl TryFrom<Vec<f64>> for Gains {
    type Error = String;
    fn try_from(v: Vec<f64>) -> Result<Self, String> {
        let arr: [f64; 7] = v.as_slice().try_into().map_err(|_| {
            format!(
                "expected 7 gains [kx, ky, ktheta, kp_r, kp_l, ki_r, ki_l], got {}",
                v.len()
            )
        })?;
        Ok(Self::from_array(arr))
    }
}

impl From<Gains> for Vec<f64> {
    fn from(g: Gains) -> Self {
        g.to_array().to_vec()
    }
}

/// An obstacle: an axis-aligned box (`center`, `size`) or a circle (`center`, `radius`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleConfig {
    pub center: Vec2or3,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub size: Option<Vec2or3>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnvironmentConfig {
    pub min: Vec2,
    pub max: Vec2,
    #[serde(default)]
    pub obstacles: Vec<ObstacleConfig>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    pub waypoints: Vec<Waypoint>,
    pub time: f64,
}

/// Which control law drives the wheels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ControllerKind {
    /// The geometric pose law with wheel PI loops ([`crate::controller`]), the seven gains.
    #[default]
    Geometric,
    /// Model-predictive control ([`crate::mpc`]); the gains are its fallback.
    Mpc,
}

impl ControllerKind {
    fn is_geometric(&self) -> bool {
        *self == ControllerKind::Geometric
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    #[serde(
        rename = "type",
        default,
        skip_serializing_if = "ControllerKind::is_geometric"
    )]
    pub kind: ControllerKind,
    pub gains: Gains,
    /// MPC's settings (only with `type: mpc`; absent, the defaults of [`MpcConfig`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mpc: Option<MpcConfig>,
}

impl ControllerConfig {
    /// MPC's settings when the law is MPC.
    pub fn mpc(&self) -> Option<MpcConfig> {
        (self.kind == ControllerKind::Mpc).then(|| self.mpc.unwrap_or_default())
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RobotType {
    DifferentialDrive,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    #[serde(rename = "type", default, skip_serializing_if = "Option::is_none")]
    pub kind: Option<RobotType>,
    pub wheel_radius: f64,
    pub base_diameter: f64,
    pub max_wheel_speed: f64,
    pub time_constant: f64,
    pub slip_r: f64,
    pub slip_l: f64,
    /// Actuation delay in whole ticks: the command given at tick `k` reaches the motor (the
    /// lag) at tick `k + delay_ticks`; before the first one arrives the motor's input is 0.
    /// Absent or 0: none. At most [`crate::limits::MAX_DELAY_TICKS`].
    #[serde(default, skip_serializing_if = "is_zero")]
    pub delay_ticks: u32,
    /// The damping ratio `zeta` of a second-order motor per wheel, `u'' = w^2 (c - u) - 2 zeta
    /// w u'` with natural frequency `w = 1 / time_constant` rad/s (discretized exactly for the
    /// command held over the tick), in [`crate::limits::MOTOR_DAMPING`]. Absent or null: the
    /// first-order lag. A `time_constant` below 1e-3 s is no lag either way.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motor_damping: Option<f64>,
}

fn is_zero(v: &u32) -> bool {
    *v == 0
}

impl RobotConfig {
    /// The fastest turn in place, `2 r u_max / L` (rad/s): both wheels at their limit in
    /// opposite directions. A reference whose heading changes by more than this times `dt`
    /// between two samples turns faster than the robot can.
    pub fn max_turn_rate(&self) -> f64 {
        2.0 * self.wheel_radius * self.max_wheel_speed / self.base_diameter
    }
}

/// Which estimator feeds the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EstimatorKind {
    /// Dead reckoning from the encoders; the controller sees it plus measurement noise.
    Dr,
    /// Extended Kalman filter: encoder prediction, pose measurement update.
    Kf,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimatorConfig {
    #[serde(rename = "type")]
    pub kind: EstimatorKind,
    pub wheel_radius: f64,
    pub base_diameter: f64,
    pub noise_pos: f64,
    pub noise_angle: f64,
    pub enc_angle_noise: f64,
    pub proc_pos_std: f64,
    pub proc_theta_std: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start: Option<Waypoint>,
}

/// The true noise of the sensors (standard deviations): what the measurements are drawn
/// with. A field left out is the estimator's own value (`estimator.noise_pos`, ...), so a
/// problem without this section has sensors exactly as noisy as its filter assumes; with it, a
/// filter with a wrong noise model can be simulated. Only the simulation reads it: the
/// estimator, MPC and identification's known noise are the estimator's values.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorsConfig {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_pos: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_angle: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub enc_angle_noise: Option<f64>,
}

impl SensorsConfig {
    /// Every factor on the true noise (randomize's noise factor).
    pub fn scale(&mut self, k: f64) {
        for v in [
            &mut self.noise_pos,
            &mut self.noise_angle,
            &mut self.enc_angle_noise,
        ]
        .into_iter()
        .flatten()
        {
            *v *= k;
        }
    }
}

/// A whole problem file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProblemConfig {
    pub sim_time: f64,
    pub time_step: f64,
    pub environment: EnvironmentConfig,
    pub start: Waypoint,
    pub goal: Waypoint,
    pub planner: PlannerConfig,
    pub controller: ControllerConfig,
    pub robot: RobotConfig,
    pub estimator: EstimatorConfig,
    /// The sensors' true noise where it differs from the estimator's assumption.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensors: Option<SensorsConfig>,
    /// Task and domain randomization applied at every reset (see [`crate::randomize`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub randomize: Option<RandomizeConfig>,
}

fn waypoint(field: &str, w: &Waypoint) -> Result<(), ConfigError> {
    magnitude(&format!("{field}[0]"), w.x, MAX_COORDINATE, "m")?;
    magnitude(&format!("{field}[1]"), w.y, MAX_COORDINATE, "m")?;
    if let Some(h) = w.heading {
        magnitude(&format!("{field}[2]"), h, MAX_HEADING, "rad")?;
    }
    Ok(())
}

impl ProblemConfig {
    /// Number of ticks: `round(sim_time / time_step) + 1`, the first at t = 0.
    pub fn n_ticks(&self) -> usize {
        (self.sim_time / self.time_step).round() as usize + 1
    }

    /// The pose the estimator starts from: `estimator.start`, or the problem's start.
    pub fn estimator_start(&self) -> Waypoint {
        self.estimator.start.unwrap_or(self.start)
    }

    /// Check every value; the error names the first field that is wrong. Every number must
    /// lie in its physical range ([`crate::limits`]), which keeps every output finite.
    pub fn validate(&self) -> Result<(), ConfigError> {
        positive("sim_time", self.sim_time)?;
        in_range("sim_time", self.sim_time, (0.0, MAX_DURATION), "s")?;
        positive("time_step", self.time_step)?;
        if self.time_step > self.sim_time {
            return Err(ConfigError::new(
                "time_step",
                format!(
                    "must be <= sim_time ({}), got {}",
                    self.sim_time, self.time_step
                ),
            ));
        }
        if self.sim_time / self.time_step > MAX_TICKS as f64 {
            return Err(ConfigError::new(
                "time_step",
                format!("sim_time / time_step must be at most {MAX_TICKS} ticks"),
            ));
        }
        in_range("time_step", self.time_step, TIME_STEP, "s")?;

        let env = &self.environment;
        for (axis, lo, hi) in [("x", env.min.x, env.max.x), ("y", env.min.y, env.max.y)] {
            magnitude(
                &format!("environment.min ({axis})"),
                lo,
                MAX_COORDINATE,
                "m",
            )?;
            magnitude(
                &format!("environment.max ({axis})"),
                hi,
                MAX_COORDINATE,
                "m",
            )?;
            if lo >= hi {
                return Err(ConfigError::new(
                    "environment.max",
                    format!("{axis} must be > environment.min ({lo}), got {hi}"),
                ));
            }
        }
        if env.obstacles.len() > MAX_OBSTACLES {
            return Err(ConfigError::new(
                "environment.obstacles",
                format!(
                    "at most {MAX_OBSTACLES} obstacles, got {}",
                    env.obstacles.len()
                ),
            ));
        }
        for (i, o) in env.obstacles.iter().enumerate() {
            let field = format!("environment.obstacles[{i}]");
            let center = format!("{field}.center");
            magnitude(&center, o.center.x, MAX_COORDINATE, "m")?;
            magnitude(&center, o.center.y, MAX_COORDINATE, "m")?;
            if let Some(z) = o.center.z {
                magnitude(&center, z, MAX_COORDINATE, "m")?;
            }
            match (o.size, o.radius) {
                (Some(s), None) => {
                    let size = format!("{field}.size");
                    for v in [Some(s.x), Some(s.y), s.z].into_iter().flatten() {
                        positive(&size, v)?;
                        in_range(&size, v, (0.0, 2.0 * MAX_COORDINATE), "m")?;
                    }
                }
                (None, Some(r)) => {
                    let radius = format!("{field}.radius");
                    positive(&radius, r)?;
                    in_range(&radius, r, (0.0, MAX_COORDINATE), "m")?;
                }
                _ => {
                    return Err(ConfigError::new(
                        field,
                        "needs exactly one of `size` (a box) or `radius` (a circle)",
                    ))
                }
            }
        }

        waypoint("start", &self.start)?;
        waypoint("goal", &self.goal)?;
        if self.planner.waypoints.len() > MAX_WAYPOINTS {
            return Err(ConfigError::new(
                "planner.waypoints",
                format!(
                    "at most {MAX_WAYPOINTS} waypoints, got {}",
                    self.planner.waypoints.len()
                ),
            ));
        }
        for (i, w) in self.planner.waypoints.iter().enumerate() {
            waypoint(&format!("planner.waypoints[{i}]"), w)?;
        }
        positive("planner.time", self.planner.time)?;
        in_range("planner.time", self.planner.time, (0.0, MAX_DURATION), "s")?;
        if self.planner.time < self.time_step {
            return Err(ConfigError::new(
                "planner.time",
                format!(
                    "must be >= time_step ({}), got {}",
                    self.time_step, self.planner.time
                ),
            ));
        }
        if self.planner.time / self.time_step > MAX_REFERENCE_SAMPLES as f64 {
            return Err(ConfigError::new(
                "planner.time",
                format!("planner.time / time_step must be at most {MAX_REFERENCE_SAMPLES} samples"),
            ));
        }

        self.controller.gains.validate("controller.gains")?;
        match (self.controller.kind, &self.controller.mpc) {
            (ControllerKind::Geometric, Some(_)) => {
                return Err(ConfigError::new(
                    "controller.mpc",
                    "only with controller.type: mpc (the geometric law has no MPC settings)",
                ))
            }
            (ControllerKind::Mpc, Some(m)) => m.validate()?,
            _ => {}
        }

        let r = &self.robot;
        positive_in("robot.wheel_radius", r.wheel_radius, WHEEL_RADIUS, "m")?;
        positive_in("robot.base_diameter", r.base_diameter, BASE_DIAMETER, "m")?;
        positive_in(
            "robot.max_wheel_speed",
            r.max_wheel_speed,
            MAX_WHEEL_SPEED,
            "rad/s",
        )?;
        up_to(
            "robot.time_constant",
            r.time_constant,
            MAX_TIME_CONSTANT,
            "s",
        )?;
        if r.delay_ticks as usize > MAX_DELAY_TICKS {
            return Err(ConfigError::new(
                "robot.delay_ticks",
                format!(
                    "must be in [0, {MAX_DELAY_TICKS}] ticks, got {}",
                    r.delay_ticks
                ),
            ));
        }
        if let Some(z) = r.motor_damping {
            in_range("robot.motor_damping", z, MOTOR_DAMPING, "")?;
        }
        for (field, s) in [("robot.slip_r", r.slip_r), ("robot.slip_l", r.slip_l)] {
            non_negative(field, s)?;
            if s >= 1.0 {
                return Err(ConfigError::new(
                    field,
                    format!("must be in [0, 1), got {s}"),
                ));
            }
        }

        let e = &self.estimator;
        positive_in("estimator.wheel_radius", e.wheel_radius, WHEEL_RADIUS, "m")?;
        positive_in(
            "estimator.base_diameter",
            e.base_diameter,
            BASE_DIAMETER,
            "m",
        )?;
        up_to("estimator.noise_pos", e.noise_pos, MAX_NOISE, "m")?;
        up_to("estimator.noise_angle", e.noise_angle, MAX_NOISE, "rad")?;
        up_to(
            "estimator.enc_angle_noise",
            e.enc_angle_noise,
            MAX_NOISE,
            "rad",
        )?;
        if let Some(s) = &self.sensors {
            for (field, v, unit) in [
                ("sensors.noise_pos", s.noise_pos, "m"),
                ("sensors.noise_angle", s.noise_angle, "rad"),
                ("sensors.enc_angle_noise", s.enc_angle_noise, "rad"),
            ] {
                if let Some(v) = v {
                    up_to(field, v, MAX_NOISE, unit)?;
                }
            }
        }
        up_to("estimator.proc_pos_std", e.proc_pos_std, MAX_NOISE, "")?;
        up_to("estimator.proc_theta_std", e.proc_theta_std, MAX_NOISE, "")?;
        if let Some(s) = &e.start {
            waypoint("estimator.start", s)?;
        }
        if let Some(rz) = &self.randomize {
            rz.validate(self)?;
        }
        Ok(())
    }

    /// The problem as YAML (what [`parse_yaml`] reads back).
    pub fn to_yaml(&self) -> String {
        // Serializing plain structs of numbers cannot fail.
        serde_norway::to_string(self).unwrap_or_default()
    }
}

/// Turn a serde error at `path` into a [`ConfigError`] that names the field.
pub(crate) fn from_serde_error(path: &str, message: &str, line: Option<usize>) -> ConfigError {
    // The YAML parser writes its own " at line L column C" and may prefix its own path.
    let stripped = strip_positions(message);
    let mut msg = stripped.as_str();
    if let Some((head, rest)) = msg.split_once(": ") {
        if !head.contains(' ') && !head.contains('`') {
            msg = rest;
        }
    }
    // serde_path_to_error writes `?` for a segment it could not name.
    let mut field = if path.is_empty() || path == "." || path.contains('?') {
        String::new()
    } else {
        path.to_string()
    };
    let mut text = msg.to_string();
    let quoted = |s: &str| s.split('`').nth(1).map(str::to_string);
    if let Some(name) = msg.strip_prefix("missing field ").and_then(quoted) {
        field = join(&field, &name);
        text = "missing field".into();
    } else if let Some(rest) = msg.strip_prefix("unknown field ") {
        if let Some(name) = quoted(rest) {
            // The tracked path already ends at the unknown key.
            if !(field == name || field.ends_with(&format!(".{name}"))) {
                field = join(&field, &name);
            }
            let expected = rest.split_once(", ").map(|(_, e)| e).unwrap_or("");
            text = if expected.is_empty() {
                "unknown key".into()
            } else {
                format!("unknown key ({expected})")
            };
        }
    } else if msg.starts_with("EOF while parsing") {
        text = "the problem is empty".into();
    } else if field.is_empty() && !msg.starts_with("invalid type") {
        text = format!("not a valid YAML problem: {msg}");
    }
    if field.is_empty() {
        field = "(document)".into();
    }
    ConfigError {
        field,
        message: text,
        line,
    }
}

/// `message` without the parser's " at line L column C" marks (the line is reported apart).
fn strip_positions(message: &str) -> String {
    let mut out = String::with_capacity(message.len());
    let mut rest = message;
    while let Some(i) = rest.find(" at line ") {
        out.push_str(&rest[..i]);
        let tail = &rest[i + " at line ".len()..];
        let tail = tail.trim_start_matches(|c: char| c.is_ascii_digit());
        let tail = tail.strip_prefix(" column ").unwrap_or(tail);
        rest = tail.trim_start_matches(|c: char| c.is_ascii_digit());
    }
    out.push_str(rest);
    out
}

fn join(parent: &str, name: &str) -> String {
    if parent.is_empty() {
        name.to_string()
    } else {
        format!("{parent}.{name}")
    }
}

/// Parse a problem from YAML text (JSON is YAML too); types and keys are checked here,
/// values by [`ProblemConfig::validate`].
pub fn parse_yaml(text: &str) -> Result<ProblemConfig, ConfigError> {
    crate::limits::check_size(text)?;
    let blank = text.lines().all(|l| {
        let t = l.trim();
        t.is_empty() || t.starts_with('#') || t == "---"
    });
    if blank {
        return Err(ConfigError::new("(document)", "the problem is empty"));
    }
    // Size, nesting and tags first: the parser's time grows fast with nesting depth.
    check_document(text)?;
    let de = serde_norway::Deserializer::from_str(text);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let line = e.inner().location().map(|l| l.line());
        from_serde_error(&e.path().to_string(), &e.inner().to_string(), line)
    })
}

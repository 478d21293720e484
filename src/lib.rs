//! # diffsim
//!
//! A differential-drive robot simulator, tick by tick: a quintic-spline planner with S-curve
//! time scaling ([`planner`]), a geometric pose controller with wheel-speed PI loops
//! ([`controller`]) or model-predictive control ([`mpc`]), a robot with saturation, motor lag
//! and slip ([`robot`]), and a
//! dead-reckoning or EKF estimator ([`estimator`]), configured by one YAML problem
//! ([`config`]). [`sim::Sim`] runs one episode; [`metrics`] scores it.
//!
//! The physics is generic over a scalar ([`real::Real`]): `f64` simulates, [`real::Dual`]
//! differentiates the same code exactly ([`sensitivity`], by the parameters of [`params`]).
//! On top of that, [`identify`] estimates the true robot from experiment logs by maximum
//! likelihood with its Fisher information, and [`design`] ranks candidate experiments by it.
//!
//! ```
//! use std::sync::Arc;
//! use diffsim::{Problem, Sim};
//!
//! let yaml = r#"
//! sim_time: 2.0
//! time_step: 0.01
//! environment: {min: [-5, -5], max: [5, 5]}
//! start: [0.0, 0.0, 0.0]
//! goal: [1.0, 0.5, 0.0]
//! planner: {waypoints: [[0.5, 0.0]], time: 1.5}
//! controller: {gains: [5.0, 5.0, 3.0, 0.4, 0.4, 0.2, 0.2]}
//! robot: {wheel_radius: 0.015, base_diameter: 0.09, max_wheel_speed: 150,
//!         time_constant: 0.0, slip_r: 0.0, slip_l: 0.0}
//! estimator: {type: kf, wheel_radius: 0.015, base_diameter: 0.09, noise_pos: 0.0,
//!             noise_angle: 0.0, enc_angle_noise: 0.0, proc_pos_std: 0.0, proc_theta_std: 0.0}
//! "#;
//! let problem = Arc::new(Problem::from_yaml_str(yaml).unwrap());
//! let mut sim = Sim::new(problem, 7);
//! let m = sim.run();
//! assert_eq!(m.ticks, 201);
//! assert!(m.final_error < 0.05);
//! ```

pub mod analysis;
pub mod config;
pub mod control;
pub mod error;
#[doc(hidden)]
pub mod fuzzing;
pub mod limits;
pub mod math;
pub mod metrics;
pub mod model;
pub mod onboard;
pub mod problem;
pub mod randomize;
pub mod real;
pub mod record;
pub mod rl;
pub mod sim;

#[cfg(feature = "python")]
mod python;

// The modules under their former paths (the crate's public paths stay).
pub use analysis::{check, design, identify, sensitivity};
pub use model::{estimator, params, planner, robot, sensors, world};
pub use rl::{batch, env};

/// The geometric law's module under its former path ([`control::geometric`]).
pub use control::geometric as controller;
/// MPC's module under its former path ([`control::mpc`]).
pub use control::mpc;

pub use config::{parse_yaml, ConfigError, Gains, ProblemConfig, SensorsConfig};
pub use math::{wrap_angle, Pose, Wheels};
pub use metrics::EpisodeMetrics;
pub use onboard::{Onboard, OnboardError, Readings};
pub use problem::Problem;
pub use sim::{simulate, Command, Sim, SimError, TickRecord, SIGNALS};

//! The physical parameters a simulation can be differentiated with respect to, by name.
//!
//! [`PhysParams<f64>`] is read from a [`ProblemConfig`]; the robot, controller and estimator
//! are built from it ([`crate::robot::Robot::from_params`] and the like), so the plain
//! simulation and a dual-number one ([`crate::sensitivity`]) start from the same numbers.
//! Slip half-widths and noise levels enter through reparameterized draws (`eps = s xi`,
//! `n = sigma z`): with the draws held fixed, the simulation is a smooth function of them.

use crate::config::{ConfigError, ProblemConfig, SensorsConfig};
use crate::control::geometric::ControlGains;
use crate::real::Real;

/// Every differentiable parameter of a problem.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PhysParams<T = f64> {
    pub gains: ControlGains<T>,
    /// The true robot.
    pub wheel_radius: T,
    pub base_diameter: T,
    pub time_constant: T,
    pub slip_r: T,
    pub slip_l: T,
    /// The estimator's (and controller's) model of the robot.
    pub est_wheel_radius: T,
    pub est_base_diameter: T,
    /// Sensor and process noise levels (standard deviations).
    pub enc_angle_noise: T,
    pub noise_pos: T,
    pub noise_angle: T,
    pub proc_pos_std: T,
    pub proc_theta_std: T,
    /// The sensors' true noise `[enc_angle_noise, noise_pos, noise_angle]` where it is not the
    /// estimator's (a problem's `sensors:` section); `None` entries follow the estimator's
    /// values, so differentiating by `estimator.noise_pos` moves both when they are one.
    pub sensors: [Option<T>; 3],
}

impl<T: Real> PhysParams<T> {
    /// The noise the measurements are drawn with: `[enc_angle_noise, noise_pos, noise_angle]`.
    pub fn true_noise(&self) -> [T; 3] {
        let own = [self.enc_angle_noise, self.noise_pos, self.noise_angle];
        std::array::from_fn(|i| self.sensors[i].unwrap_or(own[i]))
    }
}

/// One named parameter ([`Param::NAMES`] are the names Python and the CLI use: the schema's
/// paths, gains by their own names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Param {
    Kx,
    Ky,
    Ktheta,
    KpR,
    KpL,
    KiR,
    KiL,
    WheelRadius,
    BaseDiameter,
    TimeConstant,
    SlipR,
    SlipL,
    EstWheelRadius,
    EstBaseDiameter,
    EncAngleNoise,
    NoisePos,
    NoiseAngle,
    ProcPosStd,
    ProcThetaStd,
}

impl Param {
    pub const ALL: [Param; 19] = [
        Param::Kx,
        Param::Ky,
        Param::Ktheta,
        Param::KpR,
        Param::KpL,
        Param::KiR,
        Param::KiL,
        Param::WheelRadius,
        Param::BaseDiameter,
        Param::TimeConstant,
        Param::SlipR,
        Param::SlipL,
        Param::EstWheelRadius,
        Param::EstBaseDiameter,
        Param::EncAngleNoise,
        Param::NoisePos,
        Param::NoiseAngle,
        Param::ProcPosStd,
        Param::ProcThetaStd,
    ];
    pub const NAMES: [&'static str; 19] = [
        "kx",
        "ky",
        "ktheta",
        "kp_r",
        "kp_l",
        "ki_r",
        "ki_l",
        "robot.wheel_radius",
        "robot.base_diameter",
        "robot.time_constant",
        "robot.slip_r",
        "robot.slip_l",
        "estimator.wheel_radius",
        "estimator.base_diameter",
        "estimator.enc_angle_noise",
        "estimator.noise_pos",
        "estimator.noise_angle",
        "estimator.proc_pos_std",
        "estimator.proc_theta_std",
    ];

    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }

    /// The parameter of this name (also `controller.gains.kx` for a gain); an error naming
    /// it and the known names otherwise.
    pub fn parse(name: &str) -> Result<Param, ConfigError> {
        let short = name.strip_prefix("controller.gains.").unwrap_or(name);
        Self::NAMES
            .iter()
            .position(|n| *n == short)
            .map(|i| Self::ALL[i])
            .ok_or_else(|| {
                ConfigError::new(
                    "params",
                    format!(
                        "unknown parameter {name:?} (expected one of {})",
                        Self::NAMES.join(", ")
                    ),
                )
            })
    }
}

impl<T: Real> PhysParams<T> {
    /// The slot of `p`.
    pub fn get_mut(&mut self, p: Param) -> &mut T {
        let g = &mut self.gains;
        match p {
            Param::Kx => &mut g.kx,
            Param::Ky => &mut g.ky,
            Param::Ktheta => &mut g.ktheta,
            Param::KpR => &mut g.kp_r,
            Param::KpL => &mut g.kp_l,
            Param::KiR => &mut g.ki_r,
            Param::KiL => &mut g.ki_l,
            Param::WheelRadius => &mut self.wheel_radius,
            Param::BaseDiameter => &mut self.base_diameter,
            Param::TimeConstant => &mut self.time_constant,
            Param::SlipR => &mut self.slip_r,
            Param::SlipL => &mut self.slip_l,
            Param::EstWheelRadius => &mut self.est_wheel_radius,
            Param::EstBaseDiameter => &mut self.est_base_diameter,
            Param::EncAngleNoise => &mut self.enc_angle_noise,
            Param::NoisePos => &mut self.noise_pos,
            Param::NoiseAngle => &mut self.noise_angle,
            Param::ProcPosStd => &mut self.proc_pos_std,
            Param::ProcThetaStd => &mut self.proc_theta_std,
        }
    }

    /// Every parameter lifted to `T` as a constant.
    pub fn lift(p: &PhysParams) -> Self {
        let c = T::cst;
        let g = &p.gains;
        Self {
            gains: ControlGains {
                kx: c(g.kx),
                ky: c(g.ky),
                ktheta: c(g.ktheta),
                kp_r: c(g.kp_r),
                kp_l: c(g.kp_l),
                ki_r: c(g.ki_r),
                ki_l: c(g.ki_l),
            },
            wheel_radius: c(p.wheel_radius),
            base_diameter: c(p.base_diameter),
            time_constant: c(p.time_constant),
            slip_r: c(p.slip_r),
            slip_l: c(p.slip_l),
            est_wheel_radius: c(p.est_wheel_radius),
            est_base_diameter: c(p.est_base_diameter),
            enc_angle_noise: c(p.enc_angle_noise),
            noise_pos: c(p.noise_pos),
            noise_angle: c(p.noise_angle),
            proc_pos_std: c(p.proc_pos_std),
            proc_theta_std: c(p.proc_theta_std),
            sensors: p.sensors.map(|v| v.map(c)),
        }
    }
}

impl PhysParams {
    /// The parameters of a problem (its gains included).
    pub fn from_config(cfg: &ProblemConfig) -> Self {
        let (r, e) = (&cfg.robot, &cfg.estimator);
        Self {
            gains: cfg.controller.gains.into(),
            wheel_radius: r.wheel_radius,
            base_diameter: r.base_diameter,
            time_constant: r.time_constant,
            slip_r: r.slip_r,
            slip_l: r.slip_l,
            est_wheel_radius: e.wheel_radius,
            est_base_diameter: e.base_diameter,
            enc_angle_noise: e.enc_angle_noise,
            noise_pos: e.noise_pos,
            noise_angle: e.noise_angle,
            proc_pos_std: e.proc_pos_std,
            proc_theta_std: e.proc_theta_std,
            sensors: cfg
                .sensors
                .map(|s| [s.enc_angle_noise, s.noise_pos, s.noise_angle])
                .unwrap_or_default(),
        }
    }

    pub fn get(&self, p: Param) -> f64 {
        *self.clone().get_mut(p)
    }

    /// Write the parameters back into a configuration (gains included).
    pub fn apply(&self, cfg: &mut ProblemConfig) {
        let g = &self.gains;
        let cg = &mut cfg.controller.gains;
        (cg.kx, cg.ky, cg.ktheta) = (g.kx, g.ky, g.ktheta);
        (cg.kp_r, cg.kp_l, cg.ki_r, cg.ki_l) = (g.kp_r, g.kp_l, g.ki_r, g.ki_l);
        let (r, e) = (&mut cfg.robot, &mut cfg.estimator);
        r.wheel_radius = self.wheel_radius;
        r.base_diameter = self.base_diameter;
        r.time_constant = self.time_constant;
        r.slip_r = self.slip_r;
        r.slip_l = self.slip_l;
        e.wheel_radius = self.est_wheel_radius;
        e.base_diameter = self.est_base_diameter;
        e.enc_angle_noise = self.enc_angle_noise;
        e.noise_pos = self.noise_pos;
        e.noise_angle = self.noise_angle;
        e.proc_pos_std = self.proc_pos_std;
        e.proc_theta_std = self.proc_theta_std;
        let [enc, pos, angle] = self.sensors;
        cfg.sensors = self
            .sensors
            .iter()
            .any(Option::is_some)
            .then_some(SensorsConfig {
                enc_angle_noise: enc,
                noise_pos: pos,
                noise_angle: angle,
            });
    }
}

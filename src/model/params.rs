//! The physical parameters a simulation can be differentiated with respect to, by name.
//!
//! [`PhysParams<f64>`] is read from a [`ProblemConfig`]; the robot, controller and estimator
//! are built from it ([`crate::model::robot::Robot::from_params`] and the like), so the plain
//! simulation and a dual-number one ([`crate::analysis::sensitivity`]) start from the same numbers.
//! Slip half-widths and noise levels enter through reparameterized draws (`eps = s xi`,
//! `n = sigma z`): with the draws held fixed, the simulation is a smooth function of them.

use crate::config::Gains;
use serde::Serialize;

use crate::config::{ProblemConfig, SensorsConfig};
use crate::error::ConfigError;
use crate::limits::{
    BASE_DIAMETER, MAX_DELAY_TICKS, MAX_GAIN, MAX_NOISE, MAX_TIME_CONSTANT, MOTOR_DAMPING,
    WHEEL_RADIUS,
};
use crate::real::Real;

/// The seven gains over any scalar (the schema's [`Gains`] is the `f64` form).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControlGains<T = f64> {
    pub kx: T,
    pub ky: T,
    pub ktheta: T,
    pub kp_r: T,
    pub kp_l: T,
    pub ki_r: T,
    pub ki_l: T,
}

impl From<Gains> for ControlGains {
    fn from(g: Gains) -> Self {
        Self {
            kx: g.kx,
            ky: g.ky,
            ktheta: g.ktheta,
            kp_r: g.kp_r,
            kp_l: g.kp_l,
            ki_r: g.ki_r,
            ki_l: g.ki_l,
        }
    }
}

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
    /// The damping ratio of the true robot's second-order motor (`robot.motor_damping`); 0,
    /// and unused, where the problem has none (a first-order motor: its robot is built from
    /// the schema's `None`, and a derivative by it is refused).
    pub motor_damping: T,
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

/// A field of the schema that a simulation can be differentiated by ([`Param`]) or that can be
/// identified from logs (`identify::IdParam`): the one list of their names, of where each is
/// written and of its range in the schema. Identification, sensitivities, experiment design and
/// the active loop read it (Python through `diffsim_env._core.parameter_registry()`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Field {
    /// The schema's path (`robot.wheel_radius`); a gain by its own name (`kx`).
    pub name: &'static str,
    /// Where it is written: the section and its fields (one slip half-width for both wheels
    /// is two fields).
    pub section: &'static str,
    pub fields: &'static [&'static str],
    /// The values the schema accepts (a slip half-width must stay below 1: here 0.999).
    pub range: (f64, f64),
    /// The [`Param`]s it moves: itself, both wheels' slips for `robot.slip`, and for a
    /// `sensors.*` noise the `estimator.*` one (one number where the problem has no `sensors:`
    /// section; the derivative then moves the filter's assumed noise too).
    pub moves: &'static [&'static str],
    /// A whole number (`robot.delay_ticks`): never differentiated (it moves no [`Param`]),
    /// identified by profiling the likelihood over its range, with no Fisher information.
    pub integer: bool,
}

const fn field(
    name: &'static str,
    section: &'static str,
    fields: &'static [&'static str],
    range: (f64, f64),
    moves: &'static [&'static str],
) -> Field {
    Field {
        name,
        section,
        fields,
        range,
        moves,
        integer: false,
    }
}

const GAIN: (f64, f64) = (0.0, MAX_GAIN);
const SLIP: (f64, f64) = (0.0, 0.999);
const NOISE: (f64, f64) = (0.0, MAX_NOISE);
const LAG: (f64, f64) = (0.0, MAX_TIME_CONSTANT);

/// The registry: first the [`Param`]s in their order, then the fields only identification
/// names (`robot.slip`, the sensors' noise, the actuation delay: an integer).
pub const FIELDS: [Field; 25] = [
    field("kx", "controller.gains", &["kx"], GAIN, &["kx"]),
    field("ky", "controller.gains", &["ky"], GAIN, &["ky"]),
    field("ktheta", "controller.gains", &["ktheta"], GAIN, &["ktheta"]),
    field("kp_r", "controller.gains", &["kp_r"], GAIN, &["kp_r"]),
    field("kp_l", "controller.gains", &["kp_l"], GAIN, &["kp_l"]),
    field("ki_r", "controller.gains", &["ki_r"], GAIN, &["ki_r"]),
    field("ki_l", "controller.gains", &["ki_l"], GAIN, &["ki_l"]),
    field(
        "robot.wheel_radius",
        "robot",
        &["wheel_radius"],
        WHEEL_RADIUS,
        &["robot.wheel_radius"],
    ),
    field(
        "robot.base_diameter",
        "robot",
        &["base_diameter"],
        BASE_DIAMETER,
        &["robot.base_diameter"],
    ),
    field(
        "robot.time_constant",
        "robot",
        &["time_constant"],
        LAG,
        &["robot.time_constant"],
    ),
    field(
        "robot.slip_r",
        "robot",
        &["slip_r"],
        SLIP,
        &["robot.slip_r"],
    ),
    field(
        "robot.slip_l",
        "robot",
        &["slip_l"],
        SLIP,
        &["robot.slip_l"],
    ),
    field(
        "estimator.wheel_radius",
        "estimator",
        &["wheel_radius"],
        WHEEL_RADIUS,
        &["estimator.wheel_radius"],
    ),
    field(
        "estimator.base_diameter",
        "estimator",
        &["base_diameter"],
        BASE_DIAMETER,
        &["estimator.base_diameter"],
    ),
    field(
        "estimator.enc_angle_noise",
        "estimator",
        &["enc_angle_noise"],
        NOISE,
        &["estimator.enc_angle_noise"],
    ),
    field(
        "estimator.noise_pos",
        "estimator",
        &["noise_pos"],
        NOISE,
        &["estimator.noise_pos"],
    ),
    field(
        "estimator.noise_angle",
        "estimator",
        &["noise_angle"],
        NOISE,
        &["estimator.noise_angle"],
    ),
    field(
        "estimator.proc_pos_std",
        "estimator",
        &["proc_pos_std"],
        NOISE,
        &["estimator.proc_pos_std"],
    ),
    field(
        "estimator.proc_theta_std",
        "estimator",
        &["proc_theta_std"],
        NOISE,
        &["estimator.proc_theta_std"],
    ),
    field(
        "robot.motor_damping",
        "robot",
        &["motor_damping"],
        MOTOR_DAMPING,
        &["robot.motor_damping"],
    ),
    field(
        "robot.slip",
        "robot",
        &["slip_r", "slip_l"],
        SLIP,
        &["robot.slip_r", "robot.slip_l"],
    ),
    field(
        "sensors.enc_angle_noise",
        "sensors",
        &["enc_angle_noise"],
        NOISE,
        &["estimator.enc_angle_noise"],
    ),
    field(
        "sensors.noise_pos",
        "sensors",
        &["noise_pos"],
        NOISE,
        &["estimator.noise_pos"],
    ),
    field(
        "sensors.noise_angle",
        "sensors",
        &["noise_angle"],
        NOISE,
        &["estimator.noise_angle"],
    ),
    Field {
        integer: true,
        ..field(
            "robot.delay_ticks",
            "robot",
            &["delay_ticks"],
            (0.0, MAX_DELAY_TICKS as f64),
            &[],
        )
    },
];

/// The registry's entry called `name` (or, with `short`, its name without the section:
/// `wheel_radius` for `robot.wheel_radius`) among the entries `among` (indices into
/// [`FIELDS`]); an error naming `arg` and the known names otherwise.
pub fn lookup(arg: &str, name: &str, among: &[usize], short: bool) -> Result<usize, ConfigError> {
    let bare = |n: &'static str| n.split_once('.').map_or(n, |(_, s)| s);
    among
        .iter()
        .copied()
        .find(|&i| FIELDS[i].name == name || (short && bare(FIELDS[i].name) == name))
        .ok_or_else(|| {
            let known: Vec<_> = among.iter().map(|&i| FIELDS[i].name).collect();
            ConfigError::new(
                arg,
                format!(
                    "unknown parameter {name:?} (expected one of {})",
                    known.join(", ")
                ),
            )
        })
}

/// The names of the registry's entries `among`, in that order.
pub const fn names<const N: usize>(among: [usize; N]) -> [&'static str; N] {
    let mut out = [""; N];
    let mut i = 0;
    while i < N {
        out[i] = FIELDS[among[i]].name;
        i += 1;
    }
    out
}

/// One named parameter (its name is its [`FIELDS`] entry's: the schema's path, gains by
/// their own names).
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
    MotorDamping,
}

impl Param {
    pub const ALL: [Param; 20] = [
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
        Param::MotorDamping,
    ];
    /// Their entries in [`FIELDS`] (the first 20, in order).
    const FIELD: [usize; 20] = [
        0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19,
    ];
    pub const NAMES: [&'static str; 20] = names(Self::FIELD);

    pub fn name(self) -> &'static str {
        Self::NAMES[self as usize]
    }

    /// The parameter of this name (also `controller.gains.kx` for a gain); an error naming
    /// it and the known names otherwise.
    pub fn parse(name: &str) -> Result<Param, ConfigError> {
        let short = name.strip_prefix("controller.gains.").unwrap_or(name);
        lookup("params", short, &Self::FIELD, false)
            .map(|i| Self::ALL[i])
            .map_err(|e| ConfigError {
                message: e
                    .message
                    .replacen(&format!("{short:?}"), &format!("{name:?}"), 1),
                ..e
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
            Param::MotorDamping => &mut self.motor_damping,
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
            motor_damping: c(p.motor_damping),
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
            motor_damping: r.motor_damping.unwrap_or(0.0),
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
        // A first-order motor stays one (its placeholder 0 is no damping ratio).
        if r.motor_damping.is_some() {
            r.motor_damping = Some(self.motor_damping);
        }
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

#[cfg(test)]
mod registry_tests {
    use super::*;

    #[test]
    fn the_registry_names_each_field_once_and_moves_only_known_parameters() {
        let mut names: Vec<_> = FIELDS.iter().map(|f| f.name).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), FIELDS.len(), "a name twice");
        for (i, p) in Param::ALL.iter().enumerate() {
            assert_eq!(*p as usize, i);
            assert_eq!(Param::parse(p.name()).unwrap(), *p);
            assert_eq!(FIELDS[i].moves, &[p.name()]);
        }
        for f in &FIELDS {
            assert!(f.range.0 <= f.range.1, "{}", f.name);
            assert!(!f.fields.is_empty());
            for m in f.moves {
                Param::parse(m).unwrap_or_else(|e| panic!("{}: {e}", f.name));
            }
        }
        let e = Param::parse("controller.gains.kz").unwrap_err();
        assert!(e.message.contains("\"controller.gains.kz\""), "{e}");
    }

    #[test]
    fn a_registry_range_is_what_the_schema_accepts() {
        // Each field at both ends of its range is a valid problem; just past the top is not.
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/diffsim_env/problems/empty.yaml"
        ))
        .unwrap();
        let base: serde_norway::Value = serde_norway::from_str(&text).unwrap();
        for f in FIELDS.iter().filter(|f| f.section != "sensors") {
            for (v, ok) in [
                (f.range.0, true),
                (f.range.1, true),
                (f.range.1 * 1.01 + 1.0, false),
            ] {
                let mut doc = base.clone();
                let value = if f.integer {
                    serde_norway::Value::from(v.round() as u64)
                } else {
                    serde_norway::Value::from(v)
                };
                if f.section == "controller.gains" {
                    // The gains are a list in the schema's order.
                    let i = crate::config::GAIN_NAMES.iter().position(|g| *g == f.name);
                    doc["controller"]["gains"][i.unwrap()] = value;
                } else {
                    for field in f.fields {
                        doc[f.section][*field] = value.clone();
                    }
                }
                let yaml = serde_norway::to_string(&doc).unwrap();
                let cfg = crate::config::parse_yaml(&yaml).and_then(|c| c.validate().map(|_| c));
                assert_eq!(cfg.is_ok(), ok, "{} = {v}: {:?}", f.name, cfg.err());
            }
        }
    }
}

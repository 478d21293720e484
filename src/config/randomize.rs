//! The `randomize:` section of the schema (task and domain randomization) and its validation;
//! the sampler that draws each episode's task from it is `crate::randomize`.

use rand::RngExt;
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use crate::config::ProblemConfig;
use crate::error::ConfigError;
use crate::limits::{
    finite, in_range, magnitude, non_negative, num, positive, BASE_DIAMETER, MAX_COORDINATE,
    MAX_DURATION, MAX_FACTOR, MAX_HEADING, MAX_NOISE, MAX_RANDOM_WAYPOINTS, MAX_TIME_CONSTANT,
    WHEEL_RADIUS,
};

/// An inclusive range `[min, max]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Vec<f64>", into = "Vec<f64>")]
pub struct Range {
    pub min: f64,
    pub max: f64,
}

impl TryFrom<Vec<f64>> for Range {
    type Error = String;
    fn try_from(v: Vec<f64>) -> Result<Self, String> {
        match v[..] {
            [min, max] => Ok(Self { min, max }),
            _ => Err(format!(
                "expected a range [min, max], got {} numbers",
                v.len()
            )),
        }
    }
}

impl From<Range> for Vec<f64> {
    fn from(r: Range) -> Self {
        vec![r.min, r.max]
    }
}

impl Range {
    fn validate(&self, field: &str) -> Result<(), ConfigError> {
        finite(field, self.min)?;
        finite(field, self.max)?;
        if self.min > self.max {
            return Err(ConfigError::new(
                field,
                format!("min must be <= max, got [{}, {}]", self.min, self.max),
            ));
        }
        Ok(())
    }

    fn non_negative(&self, field: &str) -> Result<(), ConfigError> {
        self.validate(field)?;
        non_negative(field, self.min)
    }

    fn positive(&self, field: &str) -> Result<(), ConfigError> {
        self.validate(field)?;
        positive(field, self.min)
    }

    /// A range of factors on `base` whose products must lie in `limits`.
    fn factor(
        &self,
        field: &str,
        base: f64,
        limits: (f64, f64),
        unit: &str,
    ) -> Result<(), ConfigError> {
        self.positive(field)?;
        in_range(field, self.max, (0.0, MAX_FACTOR), "")?;
        for v in [self.min, self.max] {
            if !(limits.0..=limits.1).contains(&(base * v)) {
                return Err(ConfigError::new(
                    field,
                    format!(
                        "factor {} makes {} {unit}, outside [{}, {}] {unit}",
                        num(v),
                        num(base * v),
                        num(limits.0),
                        num(limits.1)
                    ),
                ));
            }
        }
        Ok(())
    }

    /// A uniform draw from the range.
    pub(crate) fn sample(&self, rng: &mut Xoshiro256PlusPlus) -> f64 {
        self.min + (self.max - self.min) * rng.random::<f64>()
    }
}

/// An inclusive integer range.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "Vec<u32>", into = "Vec<u32>")]
pub struct Count {
    pub min: u32,
    pub max: u32,
}

impl TryFrom<Vec<u32>> for Count {
    type Error = String;
    fn try_from(v: Vec<u32>) -> Result<Self, String> {
        match v[..] {
            [min, max] => Ok(Self { min, max }),
            [n] => Ok(Self { min: n, max: n }),
            _ => Err(format!("expected [min, max], got {} numbers", v.len())),
        }
    }
}

impl From<Count> for Vec<u32> {
    fn from(c: Count) -> Self {
        vec![c.min, c.max]
    }
}

fn default_waypoints() -> Count {
    Count { min: 2, max: 5 }
}
fn default_spread() -> f64 {
    0.8
}
fn default_margin() -> f64 {
    0.3
}
fn default_min_step() -> f64 {
    0.3
}
fn default_heading_prob() -> f64 {
    0.3
}
fn default_speed() -> f64 {
    0.5
}
fn default_settle() -> f64 {
    1.0
}

/// Random reference tracks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrackConfig {
    #[serde(default = "default_waypoints")]
    pub waypoints: Count,
    #[serde(default = "default_spread")]
    pub spread: f64,
    #[serde(default = "default_margin")]
    pub margin: f64,
    #[serde(default = "default_min_step")]
    pub min_step: f64,
    #[serde(default = "default_heading_prob")]
    pub heading_prob: f64,
    #[serde(default = "default_speed")]
    pub speed: f64,
    #[serde(default = "default_settle")]
    pub settle: f64,
}

/// Domain randomization of the true robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotRandomization {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub wheel_radius: Option<Range>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base_diameter: Option<Range>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slip: Option<Range>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_constant: Option<Range>,
}

/// The `randomize:` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomizeConfig {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track: Option<TrackConfig>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_heading: Option<Range>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot: Option<RobotRandomization>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<Range>,
}

impl RandomizeConfig {
    /// Check the ranges against the problem they randomize.
    pub fn validate(&self, cfg: &ProblemConfig) -> Result<(), ConfigError> {
        if let Some(t) = &self.track {
            let f = |name: &str| format!("randomize.track.{name}");
            if t.waypoints.min > t.waypoints.max {
                return Err(ConfigError::new(
                    f("waypoints"),
                    format!(
                        "min must be <= max, got [{}, {}]",
                        t.waypoints.min, t.waypoints.max
                    ),
                ));
            }
            if t.waypoints.max > MAX_RANDOM_WAYPOINTS {
                return Err(ConfigError::new(
                    f("waypoints"),
                    format!(
                        "at most {MAX_RANDOM_WAYPOINTS} waypoints, got max {}",
                        t.waypoints.max
                    ),
                ));
            }
            positive(&f("spread"), t.spread)?;
            if t.spread > 1.0 {
                return Err(ConfigError::new(
                    f("spread"),
                    format!("must be <= 1, got {}", t.spread),
                ));
            }
            non_negative(&f("margin"), t.margin)?;
            in_range(&f("margin"), t.margin, (0.0, MAX_COORDINATE), "m")?;
            let env = &cfg.environment;
            let (w, h) = (env.max.x - env.min.x, env.max.y - env.min.y);
            if 2.0 * t.margin >= w.min(h) {
                return Err(ConfigError::new(
                    f("margin"),
                    format!(
                        "leaves no room inside the bounds ({w} x {h} m), got {}",
                        t.margin
                    ),
                ));
            }
            non_negative(&f("min_step"), t.min_step)?;
            in_range(&f("min_step"), t.min_step, (0.0, MAX_COORDINATE), "m")?;
            non_negative(&f("heading_prob"), t.heading_prob)?;
            if t.heading_prob > 1.0 {
                return Err(ConfigError::new(
                    f("heading_prob"),
                    format!("must be in [0, 1], got {}", t.heading_prob),
                ));
            }
            positive(&f("speed"), t.speed)?;
            if t.speed > 1.0 {
                return Err(ConfigError::new(
                    f("speed"),
                    format!("must be <= 1, got {}", t.speed),
                ));
            }
            non_negative(&f("settle"), t.settle)?;
            in_range(&f("settle"), t.settle, (0.0, MAX_DURATION), "s")?;
        }
        if let Some(r) = &self.start_heading {
            r.validate("randomize.start_heading")?;
            magnitude("randomize.start_heading", r.min, MAX_HEADING, "rad")?;
            magnitude("randomize.start_heading", r.max, MAX_HEADING, "rad")?;
        }
        let e = &cfg.estimator;
        if let Some(r) = &self.robot {
            if let Some(x) = &r.wheel_radius {
                x.factor(
                    "randomize.robot.wheel_radius",
                    e.wheel_radius,
                    WHEEL_RADIUS,
                    "m",
                )?;
            }
            if let Some(x) = &r.base_diameter {
                x.factor(
                    "randomize.robot.base_diameter",
                    e.base_diameter,
                    BASE_DIAMETER,
                    "m",
                )?;
            }
            if let Some(x) = &r.slip {
                x.non_negative("randomize.robot.slip")?;
                if x.max >= 1.0 {
                    return Err(ConfigError::new(
                        "randomize.robot.slip",
                        format!("must be in [0, 1), got max {}", x.max),
                    ));
                }
            }
            if let Some(x) = &r.time_constant {
                x.non_negative("randomize.robot.time_constant")?;
                in_range(
                    "randomize.robot.time_constant",
                    x.max,
                    (0.0, MAX_TIME_CONSTANT),
                    "s",
                )?;
            }
        }
        if let Some(n) = &self.noise {
            n.non_negative("randomize.noise")?;
            in_range("randomize.noise", n.max, (0.0, MAX_FACTOR), "")?;
            let sensors = cfg.sensors.unwrap_or_default();
            let largest = [
                sensors.noise_pos,
                sensors.noise_angle,
                sensors.enc_angle_noise,
            ]
            .into_iter()
            .flatten()
            .fold(
                e.noise_pos.max(e.noise_angle).max(e.enc_angle_noise),
                f64::max,
            );
            if largest * n.max > MAX_NOISE {
                return Err(ConfigError::new(
                    "randomize.noise",
                    format!(
                        "max {} makes a noise std of {} (at most {})",
                        num(n.max),
                        num(largest * n.max),
                        num(MAX_NOISE)
                    ),
                ));
            }
        }
        Ok(())
    }
}

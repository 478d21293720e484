//! Every limit on what a caller may ask for, in one place: sizes (checked before anything is
//! allocated or looped over) and the physical range of every number of a problem (checked by
//! [`crate::config::ProblemConfig::validate`]).
//!
//! The ranges are wide (a 1 mm to 10 m wheel, a 0.1 ms to 1 s tick, coordinates within 10 km)
//! and chosen so that every accepted problem has finite outputs: with each number in its range,
//! the largest value any signal of the simulation can reach (a robot at full speed for the
//! longest episode, the PI integrators winding up for all of it, the EKF covariance growing
//! for all of it) stays far below the largest `f32` of the observations, so no tick can
//! produce an inf or a NaN. The README's "Limits and bad input" section lists them.

use crate::error::ConfigError;

// ---- sizes ----

/// Largest problem document (YAML or JSON text), in bytes.
pub const MAX_DOCUMENT_BYTES: usize = 1 << 20;
/// Deepest nesting of collections in a problem document (YAML flow brackets, block
/// indentation levels, sequence markers; Python dicts and lists). A problem needs 4.
pub const MAX_NESTING_DEPTH: usize = 32;
/// Most values (numbers, strings, collections) in a problem given as a Python dict.
pub const MAX_DOCUMENT_NODES: usize = 100_000;
/// Most obstacles in a problem.
pub const MAX_OBSTACLES: usize = 1_000;
/// Most interior waypoints a randomized track may draw (`randomize.track.waypoints`).
pub const MAX_RANDOM_WAYPOINTS: u32 = 20;
/// Most episodes of one `batch_rollout` (knob rows x seeds).
pub const MAX_ROLLOUT_EPISODES: usize = 1 << 22;
/// Most worker threads a call may ask for.
pub const MAX_THREADS: usize = 256;
/// Most ticks one batch step may run: `min(decision_ticks, ticks per episode) x num_envs`.
pub const MAX_STEP_TICKS: usize = 100_000_000;
/// Most memory a batch of environments may take (its environments, their randomized
/// episodes' references, its buffers), in bytes.
pub const MAX_BATCH_BYTES: usize = 4 << 30;

// ---- physical ranges (SI units) ----

/// `time_step` in s.
pub const TIME_STEP: (f64, f64) = (1e-4, 1.0);
/// Longest `sim_time`, `planner.time` and `randomize.track.settle`, in s.
pub const MAX_DURATION: f64 = 1e6;
/// Largest `|x|`, `|y|` of every position (bounds, obstacles, start, goal, waypoints), in m;
/// also the largest obstacle size and radius and the randomization's distances.
pub const MAX_COORDINATE: f64 = 1e4;
/// Largest `|heading|` of every pose and waypoint, in rad (about 16 turns).
pub const MAX_HEADING: f64 = 100.0;
/// Largest controller gain (each gain is in `[0, MAX_GAIN]`), also for gain bounds.
pub const MAX_GAIN: f64 = 1e4;
/// `wheel_radius` (robot and estimator) in m.
pub const WHEEL_RADIUS: (f64, f64) = (1e-3, 10.0);
/// `base_diameter` (robot and estimator) in m.
pub const BASE_DIAMETER: (f64, f64) = (1e-3, 100.0);
/// `robot.max_wheel_speed` in rad/s.
pub const MAX_WHEEL_SPEED: (f64, f64) = (1e-2, 1e4);
/// Largest `robot.time_constant` in s.
pub const MAX_TIME_CONSTANT: f64 = 1e3;
/// Longest `robot.delay_ticks`, in ticks: the robot keeps this many commands in flight (a
/// fixed ring in its state, so the state stays `Copy`; 100 ms at 10 ms ticks).
pub const MAX_DELAY_TICKS: usize = 10;
/// The range of `robot.motor_damping`, the damping ratio of a second-order motor: from
/// barely damped (a step rings for tens of periods) to far overdamped.
pub const MOTOR_DAMPING: (f64, f64) = (0.05, 5.0);
/// Largest noise standard deviation (`noise_pos` m, `noise_angle` rad, `enc_angle_noise`
/// rad, `proc_pos_std`, `proc_theta_std`).
pub const MAX_NOISE: f64 = 100.0;
/// Largest factor of a randomization range (`randomize.robot.*`, `randomize.noise`).
pub const MAX_FACTOR: f64 = 100.0;
/// Largest reward weight (`reward_scale`, `action_penalty`, `collision_penalty`).
pub const MAX_REWARD_WEIGHT: f64 = 1e6;
/// Largest magnitude of a planned reference's speeds, turn rates and accelerations (m/s, rad/s, m/s^2; a
/// sharper plan is refused: it names a cusp, not a path a robot can follow).
pub const MAX_REFERENCE_MAGNITUDE: f64 = 1e8;

/// Most ticks of one experiment log that identification reads (`diffsim identify`, the
/// active loop): about 2.8 hours of a robot logging at 100 Hz.
pub const MAX_EXPERIMENT_TICKS: usize = 1_000_000;
/// Most ticks of all the logs of one identification together.
pub const MAX_IDENTIFY_TICKS: usize = 10_000_000;

/// `field` must be a finite number in `[lo, hi]` (`unit` for the message, may be empty).
pub fn in_range(field: &str, v: f64, (lo, hi): (f64, f64), unit: &str) -> Result<(), ConfigError> {
    if v.is_finite() && lo <= v && v <= hi {
        return Ok(());
    }
    let unit = if unit.is_empty() {
        String::new()
    } else {
        format!(" {unit}")
    };
    if !v.is_finite() {
        return Err(ConfigError::new(
            field,
            format!("must be a finite number, got {v}"),
        ));
    }
    Err(ConfigError::new(
        field,
        format!(
            "must be in [{}, {}]{unit}, got {}",
            num(lo),
            num(hi),
            num(v)
        ),
    ))
}

/// A number for a message: plain when moderate (`0.001`, `150`), else in `e` notation
/// (`1e200`, `1e-100`), never hundreds of digits.
pub fn num(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 || !v.is_finite() || (1e-3..1e6).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

/// `field` must be finite with `|v| <= max`.
pub fn magnitude(field: &str, v: f64, max: f64, unit: &str) -> Result<(), ConfigError> {
    in_range(field, v, (-max, max), unit)
}

/// A problem document larger than [`MAX_DOCUMENT_BYTES`] is an error.
pub fn check_size(text: &str) -> Result<(), ConfigError> {
    if text.len() > MAX_DOCUMENT_BYTES {
        return Err(ConfigError::new(
            "(document)",
            format!(
                "{} bytes is larger than a problem may be ({MAX_DOCUMENT_BYTES} bytes)",
                text.len()
            ),
        ));
    }
    Ok(())
}

/// A problem document too large or too deeply nested to parse quickly, or using YAML tags:
/// checked on the text before the YAML parser sees it.
pub fn check_document(text: &str) -> Result<(), ConfigError> {
    check_size(text)?;
    let too_deep = |depth: usize, line: usize| ConfigError {
        field: "(document)".into(),
        message: format!("nested {depth} deep, more than a problem may be ({MAX_NESTING_DEPTH})"),
        line: Some(line),
    };
    // Quote state carries across lines (a quoted scalar may span several).
    let mut quote: Option<char> = None;
    let mut flow = 0usize;
    // Indentation of the open block collections.
    let mut blocks: Vec<usize> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let bytes: Vec<char> = raw.chars().collect();
        let mut j = 0;
        if quote.is_none() && flow == 0 {
            let indent = bytes.iter().take_while(|c| **c == ' ').count();
            let rest: String = bytes[indent..].iter().collect();
            let content = rest.trim_end();
            if !content.is_empty() && !content.starts_with('#') && !content.starts_with("---") {
                while blocks.last().is_some_and(|&b| b >= indent) {
                    blocks.pop();
                }
                blocks.push(indent);
                // `- - - x`: each sequence marker opens one more level.
                let mut k = indent;
                while k + 1 < bytes.len() && bytes[k] == '-' && bytes[k + 1] == ' ' {
                    k += 2;
                    while k < bytes.len() && bytes[k] == ' ' {
                        k += 1;
                    }
                    blocks.push(k);
                }
                if blocks.len() > MAX_NESTING_DEPTH {
                    return Err(too_deep(blocks.len(), line));
                }
            }
        }
        let mut prev = ' ';
        while j < bytes.len() {
            let c = bytes[j];
            match quote {
                Some('"') => {
                    if c == '\\' {
                        j += 1;
                    } else if c == '"' {
                        quote = None;
                    }
                }
                Some(_) => {
                    if c == '\'' {
                        if bytes.get(j + 1) == Some(&'\'') {
                            j += 1;
                        } else {
                            quote = None;
                        }
                    }
                }
                None => {
                    let starts_token = matches!(prev, ' ' | '\t' | '[' | '{' | ',' | ':');
                    match c {
                        '#' if prev == ' ' || prev == '\t' || j == 0 => break,
                        '"' | '\'' if starts_token => quote = Some(c),
                        '[' | '{' => {
                            flow += 1;
                            if flow + blocks.len() > MAX_NESTING_DEPTH {
                                return Err(too_deep(flow + blocks.len(), line));
                            }
                        }
                        ']' | '}' => flow = flow.saturating_sub(1),
                        '!' if starts_token => {
                            return Err(ConfigError {
                                field: "(document)".into(),
                                message: "YAML tags (`!name`) are not part of the problem schema"
                                    .into(),
                                line: Some(line),
                            })
                        }
                        _ => {}
                    }
                }
            }
            prev = c;
            j += 1;
        }
    }
    Ok(())
}

/// `field` must be a finite number.
pub(crate) fn finite(field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::new(
            field,
            format!("must be a finite number, got {v}"),
        ))
    }
}

/// `field` must be finite and > 0.
pub(crate) fn positive(field: &str, v: f64) -> Result<(), ConfigError> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(field, format!("must be > 0, got {v}")))
    }
}

/// `field` must be finite and >= 0.
pub(crate) fn non_negative(field: &str, v: f64) -> Result<(), ConfigError> {
    finite(field, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(field, format!("must be >= 0, got {v}")))
    }
}

/// `field` > 0 and in `range`.
pub(crate) fn positive_in(
    field: &str,
    v: f64,
    range: (f64, f64),
    unit: &str,
) -> Result<(), ConfigError> {
    positive(field, v)?;
    in_range(field, v, range, unit)
}

/// `field` in `[0, max]`.
pub(crate) fn up_to(field: &str, v: f64, max: f64, unit: &str) -> Result<(), ConfigError> {
    non_negative(field, v)?;
    in_range(field, v, (0.0, max), unit)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn documents_within_the_limits_pass() {
        let ok = "a:\n  b: [1, [2, 3]]\n  c:\n    - - 1\n      - 2\n  d: \"it's # not a comment [\"\n  e: 'x!y'\n";
        check_document(ok).unwrap();
        check_document("{\"a\": {\"b\": [1, 2]}}").unwrap();
        check_document("x: 1 # a comment with ! and [\n").unwrap();
    }

    #[test]
    fn deep_large_and_tagged_documents_fail() {
        let deep = format!("a: {}1{}", "[".repeat(40), "]".repeat(40));
        assert!(check_document(&deep)
            .unwrap_err()
            .message
            .contains("nested"));
        let mut block = String::new();
        for i in 0..40 {
            block.push_str(&format!("{}k{i}:\n", " ".repeat(i)));
        }
        assert!(check_document(&block)
            .unwrap_err()
            .message
            .contains("nested"));
        let dashes = format!("{}1\n", "- ".repeat(40));
        assert!(check_document(&dashes)
            .unwrap_err()
            .message
            .contains("nested"));
        let big = "#".repeat(MAX_DOCUMENT_BYTES + 1);
        assert!(check_document(&big).unwrap_err().message.contains("bytes"));
        let tag = "sim_time: !!float 5\n";
        let e = check_document(tag).unwrap_err();
        assert!(e.message.contains("tags") && e.line == Some(1), "{e}");
        assert!(check_document("a: [!x 1]").is_err());
    }

    #[test]
    fn range_messages_name_the_limit() {
        let e = in_range("robot.wheel_radius", 1e200, WHEEL_RADIUS, "m").unwrap_err();
        assert_eq!(
            e.to_string(),
            "robot.wheel_radius: must be in [0.001, 10] m, got 1e200"
        );
        assert!(in_range("x", f64::NAN, (0.0, 1.0), "").is_err());
        assert!(magnitude("x", -3.0, 3.0, "").is_ok());
    }
}

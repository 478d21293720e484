//! Small value types and the two scalar helpers every subsystem uses.

use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

/// A planar pose: position in m, heading in rad.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

impl Pose {
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta }
    }
}

/// A pair of wheel angular speeds in rad/s, right and left.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Wheels {
    pub r: f64,
    pub l: f64,
}

impl Wheels {
    pub const ZERO: Wheels = Wheels { r: 0.0, l: 0.0 };

    pub const fn new(r: f64, l: f64) -> Self {
        Self { r, l }
    }

    /// Both wheels clipped to `[-limit, limit]`.
    #[inline]
    pub fn clip(self, limit: f64) -> Self {
        Self {
            r: clip(self.r, limit),
            l: clip(self.l, limit),
        }
    }
}

/// Wrap an angle to `[-pi, pi)`: `(a + pi) mod 2pi - pi` with a floor modulo.
///
/// Angles already in range are returned unchanged (the floor-modulo form would round them
/// by adding and removing pi).
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    if (-PI..PI).contains(&a) {
        a
    } else {
        let w = (a + PI).rem_euclid(TAU) - PI;
        // rem_euclid can round up to exactly TAU for tiny negative inputs.
        if w >= PI {
            w - TAU
        } else {
            w
        }
    }
}

/// Clip `v` to `[-limit, limit]`; NaN stays NaN.
#[inline]
pub fn clip(v: f64, limit: f64) -> f64 {
    v.clamp(-limit, limit)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_edges() {
        assert_eq!(wrap_angle(0.0), 0.0);
        assert_eq!(wrap_angle(-PI), -PI);
        assert_eq!(wrap_angle(PI), -PI);
        assert!((wrap_angle(3.0 * PI) + PI).abs() < 1e-12);
        assert!((wrap_angle(TAU + 0.5) - 0.5).abs() < 1e-12);
        assert!((wrap_angle(-TAU - 0.5) + 0.5).abs() < 1e-12);
        assert!((wrap_angle(1e6) - (1e6f64 + PI).rem_euclid(TAU) + PI).abs() < 1e-9);
        let w = wrap_angle(-1e-300 - PI);
        assert!((-PI..PI).contains(&w));
        for i in -100..100 {
            let a = i as f64 * 0.37;
            let w = wrap_angle(a);
            assert!((-PI..PI).contains(&w), "{a} -> {w}");
            assert!(((a - w) / TAU - ((a - w) / TAU).round()).abs() < 1e-9);
        }
    }

    #[test]
    fn clip_edges() {
        assert_eq!(clip(5.0, 3.0), 3.0);
        assert_eq!(clip(-5.0, 3.0), -3.0);
        assert_eq!(clip(2.0, 3.0), 2.0);
        assert_eq!(clip(3.0, 3.0), 3.0);
        assert_eq!(clip(-0.0, 3.0), -0.0);
        assert!(clip(f64::NAN, 3.0).is_nan());
        assert_eq!(clip(f64::INFINITY, 3.0), 3.0);
        assert_eq!(Wheels::new(10.0, -10.0).clip(4.0), Wheels::new(4.0, -4.0));
    }
}

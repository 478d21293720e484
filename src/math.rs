//! Small value types and the two scalar helpers every subsystem uses.

use serde::{Deserialize, Serialize};

use crate::real::Real;
pub use crate::real::{clip, sin_cos, wrap_angle};

/// A planar pose: position in m, heading in rad (over `f64`, or a dual number for
/// derivatives, see [`crate::real`]).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose<T = f64> {
    pub x: T,
    pub y: T,
    pub theta: T,
}

impl<T> Pose<T> {
    pub const fn new(x: T, y: T, theta: T) -> Self {
        Self { x, y, theta }
    }
}

impl<T: Real> Pose<T> {
    /// A constant pose of this scalar.
    pub fn lift(p: Pose) -> Self {
        Self::new(T::cst(p.x), T::cst(p.y), T::cst(p.theta))
    }
    /// The values.
    pub fn re(&self) -> Pose {
        Pose::new(self.x.re(), self.y.re(), self.theta.re())
    }
}

/// A pair of wheel angular speeds in rad/s, right and left.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Wheels<T = f64> {
    pub r: T,
    pub l: T,
}

impl Wheels {
    pub const ZERO: Wheels = Wheels { r: 0.0, l: 0.0 };
}

impl<T> Wheels<T> {
    pub const fn new(r: T, l: T) -> Self {
        Self { r, l }
    }
}

impl<T: Real> Wheels<T> {
    /// Both wheels clipped to `[-limit, limit]`.
    #[inline]
    pub fn clip(self, limit: f64) -> Self {
        Self {
            r: self.r.clip(limit),
            l: self.l.clip(limit),
        }
    }
    /// A constant pair of this scalar.
    pub fn lift(w: Wheels) -> Self {
        Self::new(T::cst(w.r), T::cst(w.l))
    }
    /// The values.
    pub fn re(&self) -> Wheels {
        Wheels::new(self.r.re(), self.l.re())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{PI, TAU};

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
    fn sin_cos_matches_the_c_library() {
        let mut worst: f64 = 0.0;
        let mut x = -20.0;
        while x < 20.0 {
            let (s, c) = sin_cos(x);
            let (s0, c0) = x.sin_cos();
            worst = worst.max((s - s0).abs()).max((c - c0).abs());
            x += 0.000_731;
        }
        assert!(worst < 4e-16, "{worst:e}");
        for x in [0.0, -0.0, 1e-300, PI, -PI, PI / 2.0, 1e4 + 0.3, -99_999.7] {
            let (s, c) = sin_cos(x);
            let (s0, c0) = x.sin_cos();
            assert!(
                (s - s0).abs() <= 2e-16 * (1.0 + x.abs() * 1e-5),
                "{x}: {s} vs {s0}"
            );
            assert!(
                (c - c0).abs() <= 2e-16 * (1.0 + x.abs() * 1e-5),
                "{x}: {c} vs {c0}"
            );
        }
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
        assert_eq!(sin_cos(1e6), 1e6f64.sin_cos());
        let (s, c) = sin_cos(f64::NAN);
        assert!(s.is_nan() && c.is_nan());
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

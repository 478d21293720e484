//! Small value types and the two scalar helpers every subsystem uses.

use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};

use crate::real::Real;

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

/// `(sin x, cos x)`, within about 1 ulp, about twice as fast as the C library's `sincos`
/// for the angles of a simulation (|x| below 1e5; larger inputs fall back to `f64::sin_cos`).
///
/// Cody-Waite reduction by pi/2 (pi/2 split in a 33-bit head and a tail, so `n * head` is
/// exact), then the classic minimax polynomials of fdlibm's kernels on [-pi/4, pi/4].
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    const PIO2_HI: f64 = 1.570_796_326_734_125_6; // first 33 bits of pi/2
    const PIO2_LO: f64 = 6.077_100_506_506_192e-11; // pi/2 - PIO2_HI
    const S: [f64; 6] = [
        -1.666_666_666_666_663_2e-1,
        8.333_333_333_322_49e-3,
        -1.984_126_982_985_795e-4,
        2.755_731_370_707_007e-6,
        -2.505_076_025_340_686_3e-8,
        1.589_690_995_211_55e-10,
    ];
    const C: [f64; 6] = [
        4.166_666_666_666_66e-2,
        -1.388_888_888_887_411e-3,
        2.480_158_728_947_673e-5,
        -2.755_731_435_139_066_3e-7,
        2.087_572_321_298_175e-9,
        -1.135_964_755_778_819_5e-11,
    ];
    if x.is_nan() || x.abs() >= 1e5 {
        return x.sin_cos();
    }
    // Round to the nearest integer by adding 1.5 * 2^52 (no libm call without SSE4.1); the
    // low mantissa bits then hold n mod 4, negative n included.
    const SHIFT: f64 = 6_755_399_441_055_744.0;
    let t = x * std::f64::consts::FRAC_2_PI + SHIFT;
    let n = t - SHIFT;
    let y = (x - n * PIO2_HI) - n * PIO2_LO;
    let z = y * y;
    let s = y + y * z * (S[0] + z * (S[1] + z * (S[2] + z * (S[3] + z * (S[4] + z * S[5])))));
    let r = z * z * (C[0] + z * (C[1] + z * (C[2] + z * (C[3] + z * (C[4] + z * C[5])))));
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    let c = w + (((1.0 - w) - hz) + r);
    match t.to_bits() & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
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

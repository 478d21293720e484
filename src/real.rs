//! The scalar the physics is written over: `f64` for simulation, [`Dual`] for exact
//! forward-mode derivatives of the same code.
//!
//! Every subsystem (robot, controller, estimator, metrics) is generic over [`Real`]. The `f64`
//! instantiation is the simulator (its methods are the exact operations the simulator always
//! used, so results stay bit-identical); [`Dual<N>`] carries `N` partial derivatives beside the
//! value. Branches (clips, the lag cut-off, the EKF's singular-`S` guard, collisions) decide on
//! the value ([`Real::re`]); the chosen branch then carries its derivative, so a clip that is
//! active passes no derivative through.
//!
//! Why a scalar of our own rather than `num-dual`: the value part of every [`Dual`] operation
//! is the very `f64` operation of the simulator (the fast [`crate::math::sin_cos`], the same
//! wrap, `hypot`, `recip`), so the dual run's values equal the plain run's bit for bit, and a
//! derivative test can never be confused by a value that took another branch. `f64` on the
//! left of an operator also works (`2.0 * x`), which keeps the generic code readable.

// The product rule adds inside `Mul`, the quotient rule subtracts inside `Div`.
#![allow(clippy::suspicious_arithmetic_impl)]

use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

use std::f64::consts::{PI, TAU};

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

/// A real scalar: `f64` or a dual number over `f64`.
pub trait Real:
    Copy
    + Debug
    + Default
    + Send
    + Sync
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign<f64>
{
    /// A constant (no derivative).
    fn cst(x: f64) -> Self;
    /// The value.
    fn re(&self) -> f64;
    /// `c - self`.
    fn sub_from(self, c: f64) -> Self;
    /// `1 / self`.
    fn recip(self) -> Self;
    /// `c / self`.
    fn div_from(self, c: f64) -> Self;
    /// `(sin, cos)`, the simulator's fast kernel for the value.
    fn sin_cos(self) -> (Self, Self);
    fn exp(self) -> Self;
    /// Square root; the derivative at 0 is taken as 0 (the one-sided limit of a norm).
    fn sqrt(self) -> Self;
    /// `sqrt(self^2 + other^2)`; derivative 0 at the origin.
    fn hypot(self, other: Self) -> Self;
    /// Natural logarithm.
    fn ln(self) -> Self;
    /// The angle wrapped to `[-pi, pi)` (a shift by a multiple of `2 pi`: the derivative
    /// passes unchanged).
    fn wrap_angle(self) -> Self;
    /// Clipped to `[-limit, limit]`; a clipped value is the constant `+-limit`.
    fn clip(self, limit: f64) -> Self;
    /// Whether the value and every derivative are finite.
    fn is_finite(&self) -> bool;
}

impl Real for f64 {
    #[inline(always)]
    fn cst(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn re(&self) -> f64 {
        *self
    }
    #[inline(always)]
    fn sub_from(self, c: f64) -> Self {
        c - self
    }
    #[inline(always)]
    fn recip(self) -> Self {
        1.0 / self
    }
    #[inline(always)]
    fn div_from(self, c: f64) -> Self {
        c / self
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        sin_cos(self)
    }
    #[inline(always)]
    fn exp(self) -> Self {
        f64::exp(self)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn hypot(self, other: Self) -> Self {
        f64::hypot(self, other)
    }
    #[inline(always)]
    fn ln(self) -> Self {
        f64::ln(self)
    }
    #[inline(always)]
    fn wrap_angle(self) -> Self {
        wrap_angle(self)
    }
    #[inline(always)]
    fn clip(self, limit: f64) -> Self {
        self.clamp(-limit, limit)
    }
    #[inline(always)]
    fn is_finite(&self) -> bool {
        f64::is_finite(*self)
    }
}

/// A dual number `re + sum_i eps_i e_i` with `N` infinitesimal directions (`e_i e_j = 0`):
/// the value and `N` partial derivatives, propagated exactly by every operation.
#[derive(Clone, Copy, PartialEq)]
pub struct Dual<const N: usize> {
    pub re: f64,
    pub eps: [f64; N],
}

impl<const N: usize> Debug for Dual<N> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} + {:?}e", self.re, self.eps)
    }
}

impl<const N: usize> Default for Dual<N> {
    fn default() -> Self {
        Self::cst(0.0)
    }
}

impl<const N: usize> Dual<N> {
    /// The `i`-th independent variable with value `re` (derivative 1 in direction `i`).
    pub fn var(re: f64, i: usize) -> Self {
        let mut eps = [0.0; N];
        eps[i] = 1.0;
        Self { re, eps }
    }

    /// `f(re) + f'(re) eps`.
    #[inline(always)]
    fn chain(self, f: f64, df: f64) -> Self {
        Self {
            re: f,
            eps: self.eps.map(|e| e * df),
        }
    }
}

impl<const N: usize> Add for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        let mut eps = self.eps;
        for (a, b) in eps.iter_mut().zip(o.eps) {
            *a += b;
        }
        Self {
            re: self.re + o.re,
            eps,
        }
    }
}

impl<const N: usize> Sub for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        let mut eps = self.eps;
        for (a, b) in eps.iter_mut().zip(o.eps) {
            *a -= b;
        }
        Self {
            re: self.re - o.re,
            eps,
        }
    }
}

impl<const N: usize> Mul for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        Self {
            re: self.re * o.re,
            eps: std::array::from_fn(|i| self.eps[i] * o.re + self.re * o.eps[i]),
        }
    }
}

impl<const N: usize> Div for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        let re = self.re / o.re;
        let inv = 1.0 / o.re;
        Self {
            re,
            eps: std::array::from_fn(|i| (self.eps[i] - re * o.eps[i]) * inv),
        }
    }
}

impl<const N: usize> Neg for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Self {
            re: -self.re,
            eps: self.eps.map(|e| -e),
        }
    }
}

impl<const N: usize> Add<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn add(self, c: f64) -> Self {
        Self {
            re: self.re + c,
            eps: self.eps,
        }
    }
}

impl<const N: usize> Sub<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, c: f64) -> Self {
        Self {
            re: self.re - c,
            eps: self.eps,
        }
    }
}

impl<const N: usize> Mul<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, c: f64) -> Self {
        Self {
            re: self.re * c,
            eps: self.eps.map(|e| e * c),
        }
    }
}

impl<const N: usize> Div<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, c: f64) -> Self {
        let inv = 1.0 / c;
        Self {
            re: self.re / c,
            eps: self.eps.map(|e| e * inv),
        }
    }
}

impl<const N: usize> Mul<Dual<N>> for f64 {
    type Output = Dual<N>;
    #[inline(always)]
    fn mul(self, d: Dual<N>) -> Dual<N> {
        Dual {
            re: self * d.re,
            eps: d.eps.map(|e| self * e),
        }
    }
}

impl<const N: usize> AddAssign for Dual<N> {
    #[inline(always)]
    fn add_assign(&mut self, o: Self) {
        *self = *self + o;
    }
}

impl<const N: usize> SubAssign for Dual<N> {
    #[inline(always)]
    fn sub_assign(&mut self, o: Self) {
        *self = *self - o;
    }
}

impl<const N: usize> MulAssign<f64> for Dual<N> {
    #[inline(always)]
    fn mul_assign(&mut self, c: f64) {
        *self = *self * c;
    }
}

impl<const N: usize> Real for Dual<N> {
    #[inline(always)]
    fn cst(x: f64) -> Self {
        Self {
            re: x,
            eps: [0.0; N],
        }
    }
    #[inline(always)]
    fn re(&self) -> f64 {
        self.re
    }
    #[inline(always)]
    fn sub_from(self, c: f64) -> Self {
        Self {
            re: c - self.re,
            eps: self.eps.map(|e| -e),
        }
    }
    #[inline(always)]
    fn recip(self) -> Self {
        let r = 1.0 / self.re;
        self.chain(r, -r * r)
    }
    #[inline(always)]
    fn div_from(self, c: f64) -> Self {
        let q = c / self.re;
        self.chain(q, -q / self.re)
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = sin_cos(self.re);
        (self.chain(s, c), self.chain(c, -s))
    }
    #[inline(always)]
    fn exp(self) -> Self {
        let e = self.re.exp();
        self.chain(e, e)
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        let s = self.re.sqrt();
        self.chain(s, if s > 0.0 { 0.5 / s } else { 0.0 })
    }
    #[inline(always)]
    fn hypot(self, o: Self) -> Self {
        let h = self.re.hypot(o.re);
        if h > 0.0 {
            let (a, b) = (self.re / h, o.re / h);
            Self {
                re: h,
                eps: std::array::from_fn(|i| a * self.eps[i] + b * o.eps[i]),
            }
        } else {
            Self::cst(h)
        }
    }
    #[inline(always)]
    fn ln(self) -> Self {
        self.chain(self.re.ln(), 1.0 / self.re)
    }
    #[inline(always)]
    fn wrap_angle(self) -> Self {
        Self {
            re: wrap_angle(self.re),
            eps: self.eps,
        }
    }
    #[inline(always)]
    fn clip(self, limit: f64) -> Self {
        if self.re > limit {
            Self::cst(limit)
        } else if self.re < -limit {
            Self::cst(-limit)
        } else {
            self
        }
    }
    #[inline(always)]
    fn is_finite(&self) -> bool {
        self.re.is_finite() && self.eps.iter().all(|e| e.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    type D2 = Dual<2>;

    /// Central difference of `f` at `x`.
    fn fd(f: impl Fn(f64) -> f64, x: f64) -> f64 {
        let h = 1e-6 * x.abs().max(1.0);
        (f(x + h) - f(x - h)) / (2.0 * h)
    }

    #[test]
    fn derivatives_of_every_operation_match_finite_differences() {
        let x0 = 0.7;
        let y0 = -1.3;
        let x = D2::var(x0, 0);
        let y = D2::var(y0, 1);
        // f(x, y) built from every operation; its partials against central differences.
        let f = |x: D2, y: D2| -> D2 {
            let (s, c) = (x * y).sin_cos();
            (s + c * 2.0 - y / x).exp().sqrt() * x.hypot(y) + (x * x + 1.0).ln()
                - (y * 3.0).wrap_angle()
                + x.recip()
                + y.div_from(0.5)
                + 2.0 * y.sub_from(1.0)
                - (x - 4.0) / 2.0
        };
        let fx = |a: f64| f(D2::cst(a), D2::cst(y0)).re;
        let fy = |b: f64| f(D2::cst(x0), D2::cst(b)).re;
        let d = f(x, y);
        assert!((d.eps[0] - fd(fx, x0)).abs() < 1e-7, "{d:?} {}", fd(fx, x0));
        assert!((d.eps[1] - fd(fy, y0)).abs() < 1e-7, "{d:?} {}", fd(fy, y0));
    }

    #[test]
    fn values_are_the_f64_operations_bit_for_bit() {
        for &a in &[0.3, -2.9, 7.1, 1e3, -0.0] {
            let d = D2::var(a, 0);
            assert_eq!(d.sin_cos().0.re, sin_cos(a).0);
            assert_eq!(d.sin_cos().1.re, sin_cos(a).1);
            assert_eq!(d.wrap_angle().re, wrap_angle(a));
            assert_eq!(d.recip().re, 1.0 / a);
            assert_eq!(d.div_from(0.3).re, 0.3 / a);
            assert_eq!(d.hypot(D2::cst(0.4)).re, a.hypot(0.4));
            assert_eq!(d.sub_from(1.5).re, 1.5 - a);
        }
    }

    #[test]
    fn clips_and_norms_at_zero_pass_no_nan() {
        let x = D2::var(5.0, 0);
        assert_eq!(x.clip(3.0), D2::cst(3.0));
        assert_eq!(x.clip(6.0), x);
        assert_eq!((-x).clip(3.0), D2::cst(-3.0));
        let z = D2::var(0.0, 1);
        assert!(z.sqrt().is_finite() && z.hypot(z).is_finite());
        assert!(!D2::var(f64::NAN, 0).is_finite());
    }
}

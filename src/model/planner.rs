//! Reference trajectory: a quintic spline through the waypoints, traversed with an S-curve.
//!
//! **Path.** Points `P_0 = start, P_1..P_{n-1} = waypoints, P_n = goal` give `n` segments on
//! uniform knots `u_i = i h`, `h = 1/n`, of a path parameter `u in [0, 1]`. Per axis the
//! segment `i` is a quintic in the local coordinate `sigma = (u - u_i) / h in [0, 1]`:
//! `q_i(sigma) = sum_j c_ij sigma^j`, so `p'(u) = q'(sigma)/h` and `p''(u) = q''(sigma)/h^2`.
//! The coefficients minimise `sum_i int (p''')^2 du` (equal, up to the constant `h^-5`, to
//! `sum_i int_0^1 (q_i''')^2 dsigma`) subject to
//! - `p(u_i) = P_i` and `p(u_{i+1}) = P_{i+1}` on every segment;
//! - continuity of `p'` and `p''` at the interior knots;
//! - `p'(0) = (cos th_0, sin th_0)` and `p'(1) = (cos th_n, sin th_n)` where the start and goal
//!   have a heading, `0` where they do not; `p''(0) = p''(1) = 0`;
//! - `p'(u_k) = (cos th_k, sin th_k)` at an interior waypoint with a heading.
//!
//! This equality-constrained QP is solved exactly through its KKT system
//! `[2Q A^T; A 0] [c; lambda] = [0; b]` (LU, both axes at once). A sample at `u` evaluates
//! segment `min(floor(u / h), n - 1)`.
//!
//! **Time scaling.** `T = round(time/dt) dt`, `u = s(t/T)` with
//! `s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`; `dp/dt = p'(u) s'/T`,
//! `d2p/dt2 = p''(u) (s'/T)^2 + p'(u) s''/T^2`.
//!
//! **Reference signals.** `theta_d = atan2(p'_y, p'_x)`, unwrapped over time; where
//! `|p'(u)|^2 <= 1e-6` the previous heading is held (before the first valid sample, the first
//! valid heading is used). `v_d = |dp/dt|`,
//! `kappa = (x'y'' - y'x'') / (x'^2 + y'^2 + 1e-8)^1.5` in `u`, and `omega_d = kappa v_d`.

use nalgebra::DMatrix;

use crate::config::Waypoint;
use crate::math::wrap_angle;

/// `|p'(u)|^2` at or below which the path heading is undefined and held.
pub const HEADING_HOLD_EPS: f64 = 1e-6;

/// One sample of the reference trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RefSample {
    pub x: f64,
    pub y: f64,
    /// Path heading, unwrapped over time (not limited to `[-pi, pi)`).
    pub theta: f64,
    pub vx: f64,
    pub vy: f64,
    pub omega: f64,
    /// Path curvature `kappa` (1/m); `omega = kappa v`.
    pub kappa: f64,
    pub ax: f64,
    pub ay: f64,
    /// Speed `|(vx, vy)|`.
    pub v: f64,
    /// `sin theta` and `cos theta`, computed once with the sample.
    pub sin_theta: f64,
    pub cos_theta: f64,
}

/// Why a planner input cannot be solved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    #[error("the spline needs at least a start and a goal")]
    TooFewPoints,
    #[error("the spline's KKT system is singular: the waypoint constraints contradict each other")]
    Singular,
    #[error("the spline solution is not finite (waypoints too large or too many?)")]
    NotFinite,
}

/// Value, first and second derivative with respect to `u`, for both axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SplinePoint {
    pub p: [f64; 2],
    pub d1: [f64; 2],
    pub d2: [f64; 2],
}

/// The solved piecewise quintic.
#[derive(Debug, Clone, PartialEq)]
pub struct Spline {
    /// Per segment and axis, the coefficients `c_0..c_5` in the local coordinate.
    coef: Vec<[[f64; 6]; 2]>,
    kkt_residual: f64,
}

// Basis rows of q, q' and q'' at sigma = 0 and sigma = 1.
const VAL0: [f64; 6] = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0];
const VAL1: [f64; 6] = [1.0; 6];
const D1_0: [f64; 6] = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0];
const D1_1: [f64; 6] = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0];
const D2_0: [f64; 6] = [0.0, 0.0, 2.0, 0.0, 0.0, 0.0];
const D2_1: [f64; 6] = [0.0, 0.0, 2.0, 6.0, 12.0, 20.0];
/// `int_0^1 (q''')^2 = c^T Q c` on `(c3, c4, c5)`.
const JERK_Q: [[f64; 3]; 3] = [
    [36.0, 72.0, 120.0],
    [72.0, 192.0, 360.0],
    [120.0, 360.0, 720.0],
];

/// One constraint row: sparse coefficients and the right-hand side for x and y.
type Row = (Vec<(usize, f64)>, [f64; 2]);

/// Rows of the equality constraints `A c = b`.
struct Constraints {
    n_vars: usize,
    rows: Vec<Row>,
}

impl Constraints {
    fn add(&mut self, terms: &[(usize, &[f64; 6], f64)], b: [f64; 2]) {
        let mut row = Vec::with_capacity(12);
        for &(seg, basis, sign) in terms {
            for (j, &c) in basis.iter().enumerate() {
                if c != 0.0 {
                    row.push((6 * seg + j, sign * c));
                }
            }
        }
        debug_assert!(row.iter().all(|&(i, _)| i < self.n_vars));
        self.rows.push((row, b));
    }
}

fn direction(heading: Option<f64>, h: f64) -> [f64; 2] {
    match heading {
        Some(th) => [h * th.cos(), h * th.sin()],
        None => [0.0, 0.0],
    }
}

impl Spline {
    /// Solve the spline through `points` (start, waypoints, goal).
    pub fn fit(points: &[Waypoint]) -> Result<Self, PlanError> {
        if points.len() < 2 {
            return Err(PlanError::TooFewPoints);
        }
        let n = points.len() - 1;
        let h = 1.0 / n as f64;
        let mut cons = Constraints {
            n_vars: 6 * n,
            rows: Vec::with_capacity(5 * n + 2),
        };
        for i in 0..n {
            let (a, b) = (points[i], points[i + 1]);
            cons.add(&[(i, &VAL0, 1.0)], [a.x, a.y]);
            cons.add(&[(i, &VAL1, 1.0)], [b.x, b.y]);
        }
        for i in 0..n.saturating_sub(1) {
            cons.add(&[(i, &D1_1, 1.0), (i + 1, &D1_0, -1.0)], [0.0, 0.0]);
            cons.add(&[(i, &D2_1, 1.0), (i + 1, &D2_0, -1.0)], [0.0, 0.0]);
            if let Some(th) = points[i + 1].heading {
                cons.add(&[(i + 1, &D1_0, 1.0)], direction(Some(th), h));
            }
        }
        cons.add(&[(0, &D1_0, 1.0)], direction(points[0].heading, h));
        cons.add(&[(0, &D2_0, 1.0)], [0.0, 0.0]);
        cons.add(&[(n - 1, &D1_1, 1.0)], direction(points[n].heading, h));
        cons.add(&[(n - 1, &D2_1, 1.0)], [0.0, 0.0]);

        let nv = cons.n_vars;
        let m = cons.rows.len();
        let dim = nv + m;
        let mut kkt = DMatrix::<f64>::zeros(dim, dim);
        for seg in 0..n {
            for a in 0..3 {
                for b in 0..3 {
                    kkt[(6 * seg + 3 + a, 6 * seg + 3 + b)] = 2.0 * JERK_Q[a][b];
                }
            }
        }
        let mut rhs = DMatrix::<f64>::zeros(dim, 2);
        for (r, (row, b)) in cons.rows.iter().enumerate() {
            for &(col, v) in row {
                kkt[(nv + r, col)] = v;
                kkt[(col, nv + r)] = v;
            }
            rhs[(nv + r, 0)] = b[0];
            rhs[(nv + r, 1)] = b[1];
        }
        let sol = kkt.clone().lu().solve(&rhs).ok_or(PlanError::Singular)?;
        if sol.iter().any(|v| !v.is_finite()) {
            return Err(PlanError::NotFinite);
        }
        let residual = (&kkt * &sol - &rhs).amax();
        let scale = rhs.amax().max(1.0);
        if residual.is_nan() || residual > 1e-6 * scale {
            return Err(PlanError::Singular);
        }
        let coef = (0..n)
            .map(|seg| {
                let mut c = [[0.0; 6]; 2];
                for (axis, ca) in c.iter_mut().enumerate() {
                    for (j, cj) in ca.iter_mut().enumerate() {
                        *cj = sol[(6 * seg + j, axis)];
                    }
                }
                c
            })
            .collect();
        Ok(Self {
            coef,
            kkt_residual: residual,
        })
    }

    /// Number of segments.
    pub fn segments(&self) -> usize {
        self.coef.len()
    }

    /// Largest absolute residual of the KKT system at the solution.
    pub fn kkt_residual(&self) -> f64 {
        self.kkt_residual
    }

    /// Position and derivatives in `u` at `u` in `[0, 1]` (a knot belongs to the later segment).
    pub fn eval(&self, u: f64) -> SplinePoint {
        let n = self.coef.len();
        let h = 1.0 / n as f64;
        let seg = ((u / h).floor().max(0.0) as usize).min(n - 1);
        let s = (u - seg as f64 * h) / h;
        let mut out = SplinePoint {
            p: [0.0; 2],
            d1: [0.0; 2],
            d2: [0.0; 2],
        };
        for axis in 0..2 {
            let c = &self.coef[seg][axis];
            let p = c[0] + s * (c[1] + s * (c[2] + s * (c[3] + s * (c[4] + s * c[5]))));
            let d1 = c[1] + s * (2.0 * c[2] + s * (3.0 * c[3] + s * (4.0 * c[4] + s * 5.0 * c[5])));
            let d2 = 2.0 * c[2] + s * (6.0 * c[3] + s * (12.0 * c[4] + s * 20.0 * c[5]));
            out.p[axis] = p;
            out.d1[axis] = d1 / h;
            out.d2[axis] = d2 / (h * h);
        }
        out
    }
}

/// Path curvature from the first and second derivatives in `u`:
/// `(x'y'' - y'x'') / (x'^2 + y'^2 + 1e-8)^1.5` (the `1e-8` keeps it finite where the path stops).
#[inline]
pub fn curvature(d1: [f64; 2], d2: [f64; 2]) -> f64 {
    let [x1, y1] = d1;
    let [x2, y2] = d2;
    (x1 * y2 - y1 * x2) / (x1 * x1 + y1 * y1 + 1e-8).powf(1.5)
}

/// The S-curve `s(tau)` and its first two derivatives in `tau`.
#[inline]
pub fn s_curve(tau: f64) -> (f64, f64, f64) {
    let t2 = tau * tau;
    let t3 = t2 * tau;
    (
        10.0 * t3 - 15.0 * t3 * tau + 6.0 * t3 * t2,
        30.0 * t2 - 60.0 * t3 + 30.0 * t2 * t2,
        60.0 * tau - 180.0 * t2 + 120.0 * t3,
    )
}

/// The reference sampled at `t = k dt` for `k = 0 ..= round(time/dt)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    samples: Vec<RefSample>,
}

impl Reference {
    /// Plan the spline through `points` and sample it with time scaling over `time` s.
    pub fn plan(points: &[Waypoint], time: f64, dt: f64) -> Result<Self, PlanError> {
        let spline = Spline::fit(points)?;
        let fallback = points[0].heading.unwrap_or(0.0);
        Ok(Self::sample(&spline, time, dt, fallback))
    }

    /// Sample a solved spline; `fallback_heading` is used if the path never has a tangent.
    pub fn sample(spline: &Spline, time: f64, dt: f64, fallback_heading: f64) -> Self {
        let (steps, big_t) = Self::steps(time, dt);
        let mut samples = Vec::with_capacity(steps + 1);
        let mut raw_heading = Vec::with_capacity(steps + 1);
        for i in 0..=steps {
            let (sample, tangent) = Self::sample_at(spline, i as f64 * dt, big_t);
            raw_heading.push(tangent);
            samples.push(sample);
        }
        // Unwrapped heading with holds.
        let first = raw_heading.iter().flatten().next().copied();
        let mut prev = first.unwrap_or(fallback_heading);
        for (sample, raw) in samples.iter_mut().zip(&raw_heading) {
            if let Some(a) = raw {
                prev += wrap_angle(a - prev);
            }
            sample.theta = prev;
            (sample.sin_theta, sample.cos_theta) = prev.sin_cos();
        }
        Self { samples }
    }

    /// The number of steps and the traversal time `T = round(time/dt) dt` (at least one step).
    pub fn steps(time: f64, dt: f64) -> (usize, f64) {
        let steps = (time / dt).round().max(1.0) as usize;
        (steps, steps as f64 * dt)
    }

    /// The sample at time `t` of a traversal in `big_t`, without its heading (`theta` 0), and
    /// the path's tangent direction there if it has one.
    pub fn sample_at(spline: &Spline, t: f64, big_t: f64) -> (RefSample, Option<f64>) {
        let tau = (t / big_t).min(1.0);
        let (s, ds, dds) = s_curve(tau);
        let du = ds / big_t;
        let ddu = dds / (big_t * big_t);
        let sp = spline.eval(s);
        let [x1, y1] = sp.d1;
        let [x2, y2] = sp.d2;
        let vx = x1 * du;
        let vy = y1 * du;
        let v = vx.hypot(vy);
        let kappa = curvature(sp.d1, sp.d2);
        let tangent2 = x1 * x1 + y1 * y1;
        let sample = RefSample {
            x: sp.p[0],
            y: sp.p[1],
            theta: 0.0,
            vx,
            vy,
            omega: kappa * v,
            kappa,
            ax: x2 * du * du + x1 * ddu,
            ay: y2 * du * du + y1 * ddu,
            v,
            sin_theta: 0.0,
            cos_theta: 1.0,
        };
        (sample, (tangent2 > HEADING_HOLD_EPS).then(|| y1.atan2(x1)))
    }

    /// All samples, `samples()[k]` at `t = k dt`.
    pub fn samples(&self) -> &[RefSample] {
        &self.samples
    }

    /// The largest change of heading between two consecutive samples (rad) and the index of
    /// the later one; `(0, 0)` for a single sample. The headings are unwrapped, so a reversal
    /// (a cusp: the tangent flips between two samples) shows as a step of about `pi`, however
    /// small the analytic `omega` next to it reads.
    pub fn max_heading_step(&self) -> (f64, usize) {
        self.samples
            .windows(2)
            .enumerate()
            .map(|(i, w)| ((w[1].theta - w[0].theta).abs(), i + 1))
            .fold((0.0, 0), |a, b| if b.0 > a.0 { b } else { a })
    }

    /// The first sample at which the speed dips below `fraction` of the smaller of its peaks
    /// before and after (a slowdown towards zero between the start ramp and the final stop),
    /// or `None`. A ramp up or down never counts: there the speed is its own peak on one side.
    pub fn speed_dip(&self, fraction: f64) -> Option<usize> {
        let mut after = vec![0.0f64; self.samples.len()];
        let mut peak = 0.0f64;
        for (a, s) in after.iter_mut().zip(&self.samples).rev() {
            peak = peak.max(s.v);
            *a = peak;
        }
        let mut before = 0.0f64;
        self.samples.iter().zip(after).position(|(s, after)| {
            before = before.max(s.v);
            s.v < fraction * before.min(after)
        })
    }

    /// The sample used at tick `k`: the planner's sample, or the last once `k dt` passes `T`.
    #[inline]
    pub fn at_tick(&self, k: usize) -> &RefSample {
        &self.samples[self.index_at_tick(k)]
    }

    /// Index of the sample used at tick `k`.
    #[inline]
    pub fn index_at_tick(&self, k: usize) -> usize {
        k.min(self.samples.len() - 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn pts() -> Vec<Waypoint> {
        vec![
            Waypoint::with_heading(0.0, 0.0, 0.0),
            Waypoint::with_heading(0.5, 0.0, -1.57),
            Waypoint::with_heading(1.0, 0.5, 1.57),
            Waypoint::with_heading(2.0, 1.0, 1.57),
        ]
    }

    #[test]
    fn passes_every_waypoint_with_its_heading() {
        let p = pts();
        let s = Spline::fit(&p).unwrap();
        let n = s.segments();
        assert_eq!(n, 3);
        for (i, w) in p.iter().enumerate() {
            let u = i as f64 / n as f64;
            let e = s.eval(u);
            assert!((e.p[0] - w.x).abs() < 1e-12 && (e.p[1] - w.y).abs() < 1e-12);
            let th = w.heading.unwrap();
            assert!((e.d1[0] - th.cos()).abs() < 1e-10, "{i}: {:?}", e.d1);
            assert!((e.d1[1] - th.sin()).abs() < 1e-10, "{i}: {:?}", e.d1);
        }
        // p''(0) = p''(1) = 0, continuity of p' and p'' at the knots.
        assert!(s.eval(0.0).d2.iter().all(|v| v.abs() < 1e-9));
        assert!(s.eval(1.0).d2.iter().all(|v| v.abs() < 1e-9));
        for k in 1..n {
            let u = k as f64 / n as f64;
            let (a, b) = (s.eval(u - 1e-9), s.eval(u));
            for axis in 0..2 {
                assert!((a.d1[axis] - b.d1[axis]).abs() < 1e-6);
                assert!((a.d2[axis] - b.d2[axis]).abs() < 1e-5);
            }
        }
        assert!(s.kkt_residual() < 1e-11, "{}", s.kkt_residual());
    }

    #[test]
    fn straight_line_without_headings_is_exact() {
        // No headings: p'(0) = p'(1) = 0, one segment: the minimum-jerk line.
        let s = Spline::fit(&[Waypoint::new(0.0, 0.0), Waypoint::new(3.0, 0.0)]).unwrap();
        for i in 0..=10 {
            let u = i as f64 / 10.0;
            let e = s.eval(u);
            let (pos, _, _) = s_curve(u);
            assert!((e.p[0] - 3.0 * pos).abs() < 1e-12);
            assert_eq!(e.p[1], 0.0);
        }
        let r = Reference::plan(
            &[Waypoint::new(0.0, 0.0), Waypoint::new(3.0, 0.0)],
            2.0,
            0.01,
        )
        .unwrap();
        let samples = r.samples();
        assert_eq!(samples.len(), 201);
        assert!(samples
            .iter()
            .all(|s| s.theta == 0.0 && s.omega.abs() < 1e-12));
        assert!((samples[200].x - 3.0).abs() < 1e-12);
        assert!(samples[200].v.abs() < 1e-12);
        // Integrating the velocity gives the position.
        let dist: f64 = samples
            .windows(2)
            .map(|w| 0.5 * (w[0].vx + w[1].vx) * 0.01)
            .sum();
        assert!((dist - 3.0).abs() < 1e-3, "{dist}");
        assert_eq!(r.at_tick(10_000), &samples[200]);
        assert_eq!(r.index_at_tick(7), 7);
    }

    #[test]
    fn heading_is_unwrapped_and_held() {
        // A full loop: heading must grow continuously past pi.
        let p = vec![
            Waypoint::with_heading(0.0, 0.0, 0.0),
            Waypoint::with_heading(1.0, 1.0, FRAC_PI_2),
            Waypoint::with_heading(0.0, 2.0, std::f64::consts::PI),
            Waypoint::with_heading(-1.0, 1.0, -FRAC_PI_2),
            Waypoint::with_heading(0.0, 0.01, 0.0),
        ];
        let r = Reference::plan(&p, 8.0, 0.01).unwrap();
        let s = r.samples();
        for w in s.windows(2) {
            assert!((w[1].theta - w[0].theta).abs() < 0.5);
        }
        assert!(s.last().unwrap().theta > 5.0, "{}", s.last().unwrap().theta);
    }

    #[test]
    fn degenerate_inputs_give_finite_references() {
        let cases = vec![
            // equal consecutive waypoints
            vec![
                Waypoint::new(0.0, 0.0),
                Waypoint::new(1.0, 0.0),
                Waypoint::new(1.0, 0.0),
                Waypoint::new(2.0, 1.0),
            ],
            // turning on the spot
            vec![
                Waypoint::with_heading(0.0, 0.0, 0.0),
                Waypoint::with_heading(0.0, 0.0, FRAC_PI_2),
            ],
            // start = goal, no headings: the reference stands still
            vec![Waypoint::new(1.0, 1.0), Waypoint::new(1.0, 1.0)],
        ];
        for p in cases {
            let r = Reference::plan(&p, 3.0, 0.01).unwrap();
            for s in r.samples() {
                for v in [s.x, s.y, s.theta, s.vx, s.vy, s.omega, s.ax, s.ay, s.v] {
                    assert!(v.is_finite(), "{p:?}: {s:?}");
                }
            }
        }
        assert_eq!(
            Spline::fit(&[Waypoint::new(0.0, 0.0)]),
            Err(PlanError::TooFewPoints)
        );
    }

    #[test]
    fn heading_steps_and_speed_dips_are_read_off_the_samples() {
        let sample = |theta: f64, v: f64| RefSample {
            theta,
            v,
            ..RefSample::default()
        };
        let r = Reference {
            samples: [
                (0.0, 0.0),
                (0.1, 0.5),
                (0.2, 1.0),
                (3.2, 0.01),
                (3.3, 0.8),
                (3.3, 0.0),
            ]
            .iter()
            .map(|&(th, v)| sample(th, v))
            .collect(),
        };
        assert_eq!(r.max_heading_step(), (3.2 - 0.2, 3));
        // 0.01 is 1.25% of the smaller peak on either side (0.8): a dip below 2%, not below 1%.
        assert_eq!(r.speed_dip(0.02), Some(3));
        assert_eq!(r.speed_dip(0.01), None);
        // Ramps up and down alone never count.
        let ramp = Reference {
            samples: [0.0, 0.2, 1.0, 0.3, 0.0]
                .iter()
                .map(|&v| sample(0.0, v))
                .collect(),
        };
        assert_eq!(ramp.speed_dip(0.99), None);
        assert_eq!(ramp.max_heading_step(), (0.0, 0));
    }

    #[test]
    fn planner_rejects_unsolvable_input() {
        let huge = Waypoint::new(f64::MAX, f64::MAX);
        let err = Reference::plan(&[Waypoint::new(0.0, 0.0), huge], 1.0, 0.01).unwrap_err();
        assert!(
            matches!(err, PlanError::NotFinite | PlanError::Singular),
            "{err:?}"
        );
    }
}

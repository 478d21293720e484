//! Model-predictive control: the second control law (`controller: {type: mpc}`).
//!
//! **Model** (the controller's, never the true robot's): the state is the pose and the motor
//! outputs, `s = (x, y, th, u_r, u_l)`, the input the wheel commands `c = (c_r, c_l)`, bounded
//! by `+-max_wheel_speed`. One tick is the robot's own sequence without slip (its mean is
//! none), the same functions (`Robot::predict`: [`crate::model::robot::motor_lag`], then
//! [`crate::model::robot::kinematics`]): `u <- alpha u + (1 - alpha) c` with `alpha = exp(-dt / tau)`, then
//! `v = r (u_r + u_l) / 2`, `omega = r (u_r - u_l) / L`, `x += v cos th dt`,
//! `y += v sin th dt`, `th += omega dt`, with the estimator's `r` and `L` and the MPC
//! section's `tau` (default: the problem's nominal `robot.time_constant`; for a randomized
//! problem, the base problem's, never the drawn robot's). The state it starts from each tick is
//! what the geometric law sees: the estimate of the pose and the encoder speeds.
//!
//! **Problem.** Over a horizon of `N` ticks, with `r_j` the reference sample of tick `k + j`
//! (the pose after `j` ticks is paired with `r_j`, as the tracking cost pairs them), minimise
//!
//! `sum_{j=1..N} q_p |p_j - r_j|^2 + q_th wrap(th_j - th_{r,j})^2
//!  + sum_{j=0..N-1} q_u |(c_j - c*_j) / u_max|^2 + q_d |(c_j - c_{j-1}) / u_max|^2`
//!
//! subject to the model and `|c_j| <= u_max`, where `c*_j` is the command that keeps the
//! model on the reference (the reference's wheel speeds `(v_d +- omega_d L/2) / r` through the
//! inverse lag) and `c_{-1}` the command applied at the previous tick.
//!
//! **Method.** Linear time-varying MPC: the model is linearized around the reference (exactly
//! affine in the deviations, with the reference's own one-tick residual as the affine term;
//! the model's tick run on a dual-number state gives both the residual and the Jacobians),
//! which makes the problem a box-constrained QP in `2N` commands. It is solved by box-DDP
//! (Tassa, Mansard and Todorov, 2014) on the 7-dimensional state (the deviation of `s` and of
//! the previous command, for the rate term): a Riccati backward pass per iteration whose
//! per-tick 2-variable box QP is solved exactly, feedback only in the unclamped directions, and
//! a forward pass with a backtracking step. Without active bounds one iteration solves it;
//! each tick starts from the previous solution shifted by one tick (warm start). It stops
//! when no command moves by more than `tolerance x u_max` between iterations; a solve that
//! has not converged in `max_iterations` (or is not finite) is not used: that tick takes the
//! geometric law's command and counts as a fallback (`mpc_fallbacks` in the metrics).
//!
//! **Variants**, each a setting of the same section (the defaults are the plain law above, bit
//! for bit); one model, one solver, every command clipped, fallbacks counted:
//!
//! - *Cascaded* (`inner: pi`): the solve's command is the wheel-speed reference `u*` of the
//!   geometric law's wheel PI loops ([`crate::control::geometric::Controller::wheel_loops`],
//!   with `controller.gains`' `kp_r, kp_l, ki_r, ki_l`, their integrators shared with the
//!   fallback), which act on the encoders every tick; the rate term compares MPC's own
//!   references. With kp = ki = 0 it is the plain law.
//! - *Move-blocking in time* (`resolve_every: M`): a solve every `M` ticks; the ticks between
//!   take the kept solution's command of their tick (`k - k_solve`), with no solve (a tick
//!   past a failed solve too, while the kept plan is younger than `M`). The warm start shifts
//!   the kept solution by `M` ticks.
//! - *The error in the path frame* (`along`): the position term becomes
//!   `q_p e_lat^2 + q_along e_along^2`, the error rotated into the reference's frame at its own
//!   time (`position` then weighs the lateral error; `along = position` is the isotropic cost).
//! - *Terminal cost* (`terminal: riccati`): the state cost of the last step is replaced by
//!   `z' P z`, `P` from the discrete Riccati equation of the last step's linearization with the
//!   stage cost's quadratic part (position, heading, effort, the rate term as a cross term on
//!   the previous command; [`riccati_step`]). Bounded: an episode's first solve runs up to
//!   [`TERMINAL_FIRST_STEPS`] fixed-point steps from the stage's state cost, each later one up to
//!   [`TERMINAL_STEPS`] from the last kept solve's `P` (the linearization moves little per
//!   tick); they stop early once converged. Where the last step is not stabilizable (a
//!   reference at rest cannot correct a lateral error) the steps do not converge and `P` is the
//!   cost-to-go of that many more steps.
//! - *Move-blocking of the commands* (`block: b`, dividing the horizon): one command deviation
//!   from the nominal held over each block of `b` ticks, so the QP has `N / b` steps: the
//!   model's `b` ticks of a block run on the dual state give its Jacobians, the state cost is
//!   taken at each block's end weighted by `b` (position, heading and effort weights times `b`;
//!   the rate at a block's start only), and the bounds hold at every tick of the block. A
//!   horizon of `N` ticks costs about the linearization of `N` ticks plus the Riccati passes of
//!   `N / b` steps. The prediction is then the poses at the blocks' ends.

use nalgebra::{SMatrix, SVector};

pub use crate::config::mpc::{
    Inner, MpcConfig, Terminal, MAX_HORIZON, MAX_ITERATIONS, MAX_WEIGHT, PATH_WEIGHT_NAMES,
    WEIGHT_NAMES,
};
use crate::config::ProblemConfig;
use crate::math::{wrap_angle, Pose, Wheels};
use crate::model::planner::Reference;
use crate::model::robot::{lag_alpha, motor_lag_input, wheel_speeds, Robot, RobotState};
use crate::real::Dual;

/// The dimension of the deviation state: pose (3), motor outputs (2), previous command (2).
pub const NZ: usize = 7;
type Vz = SVector<f64, NZ>;
/// A matrix over the deviation state (the model's `A`, the terminal `P`).
pub type Mzz = SMatrix<f64, NZ, NZ>;
type Muz = SMatrix<f64, 2, NZ>;
/// The model's input matrix `B` (and the stage cost's cross term `N`).
pub type Mzu = SMatrix<f64, NZ, 2>;
/// A matrix over the two commands (the stage cost's `R`).
pub type Muu = SMatrix<f64, 2, 2>;
type Vu = SVector<f64, 2>;

/// Riccati steps of the terminal cost at an episode's first solve (from the stage's state
/// cost), and at each later one (from the last kept solve's `P`).
pub const TERMINAL_FIRST_STEPS: usize = 200;
pub const TERMINAL_STEPS: usize = 4;

/// The dual number of the model's per-tick Jacobians: pose (3), motor outputs (2), command (2).
type D = Dual<7>;

/// The controller's fixed model, from a problem.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mpc {
    cfg: MpcConfig,
    /// The robot as the controller models it ([`crate::model::robot::Robot::predict`], run on
    /// a dual-number state for the Jacobians): the estimator's wheel radius and base, the MPC
    /// section's lag, no slip.
    model: Robot,
    /// `1 / r` and `L` of the model, for the reference's wheel speeds.
    inv_r: f64,
    l: f64,
    /// The model's lag, `alpha = exp(-dt / tau)` and `1 - alpha`, for the nominal commands.
    alpha: f64,
    beta: f64,
    umax: f64,
}

/// The warm start, the last prediction and the scratch of the solver; one per simulation.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MpcState {
    /// The last used solution's commands (absolute, rad/s), `N` of them: the warm start.
    commands: Vec<[f64; 2]>,
    /// The command applied at the previous tick.
    prev: [f64; 2],
    /// The last used solution's predicted poses after 1..N ticks.
    predicted: Vec<[f64; 3]>,
    /// The latest solve's commands and prediction, kept only once the robot is given its
    /// command ([`Mpc::applied`]): a solve whose command is not used changes nothing.
    candidate: Vec<[f64; 2]>,
    candidate_predicted: Vec<[f64; 3]>,
    /// The tick of the kept solution's first command, and of the candidate's.
    plan_tick: usize,
    candidate_tick: usize,
    /// Whether the latest [`Mpc::solve`] solved (rather than took its kept plan's next
    /// command): only then is there a candidate to keep.
    fresh: bool,
    /// The terminal cost's `P` of the kept solution and of the candidate (`terminal: riccati`).
    terminal: Option<Mzz>,
    candidate_terminal: Option<Mzz>,
    /// Solves run since the episode's start (a plan's ticks between them are not solves).
    solves: usize,
    scratch: Scratch,
}

#[derive(Debug, Clone, PartialEq, Default)]
struct Scratch {
    a: Vec<Mzz>,
    b: Vec<Mzu>,
    d: Vec<Vz>,
    /// Nominal commands `c*_j` and their bounds as deviations.
    cref: Vec<Vu>,
    lo: Vec<Vu>,
    hi: Vec<Vu>,
    /// Current iterate (deviations) and the candidate.
    z: Vec<Vz>,
    u: Vec<Vu>,
    zn: Vec<Vz>,
    un: Vec<Vu>,
    kff: Vec<Vu>,
    kfb: Vec<Muz>,
    /// `c*_j - c*_{j-1}` (with the applied previous command for `j = 0`), for the rate term.
    dc: Vec<Vu>,
    /// Per tick of the horizon (the vectors above are per step, a block of ticks): the
    /// nominal commands, and the reference's wheel speeds (one more).
    ct: Vec<Vu>,
    wt: Vec<Vu>,
    /// With the error in the path frame: the position weight `[W00, W01, W11]` of the state
    /// after each step (index 0 unused).
    wp: Vec<[f64; 3]>,
    /// The terminal cost's `P` of this solve (`terminal: riccati`).
    p: Mzz,
}

impl MpcState {
    /// Back to the start of an episode (the scratch's allocations are kept).
    pub fn reset(&mut self) {
        self.commands.clear();
        self.predicted.clear();
        self.candidate.clear();
        self.candidate_predicted.clear();
        self.prev = [0.0; 2];
        self.plan_tick = 0;
        self.candidate_tick = 0;
        self.fresh = false;
        self.terminal = None;
        self.candidate_terminal = None;
        self.solves = 0;
    }

    /// Solves run since the episode's start.
    pub fn solves(&self) -> usize {
        self.solves
    }

    /// The kept solution's commands (rad/s), one a tick of its horizon from its solve's tick
    /// (empty before the first).
    pub fn plan(&self) -> &[[f64; 2]] {
        &self.commands
    }

    /// The predicted poses of the last solve, after 1..N ticks (empty before the first).
    pub fn predicted(&self) -> &[[f64; 3]] {
        &self.predicted
    }
}

impl Mpc {
    pub fn from_config(cfg: &ProblemConfig, mpc: &MpcConfig) -> Self {
        let tau = mpc.time_constant.unwrap_or(cfg.robot.time_constant);
        let (r, l) = (cfg.estimator.wheel_radius, cfg.estimator.base_diameter);
        let umax = cfg.robot.max_wheel_speed;
        let alpha = lag_alpha(cfg.time_step, tau);
        let model = Robot::new(r, l, umax, tau, (0.0, 0.0), cfg.time_step);
        Self {
            cfg: *mpc,
            model,
            inv_r: 1.0 / r,
            l,
            alpha,
            beta: 1.0 - alpha,
            umax,
        }
    }

    pub fn config(&self) -> &MpcConfig {
        &self.cfg
    }

    /// The commands for tick `k` from the estimate and the encoder speeds; `None` when the
    /// solve did not converge (the caller falls back). The solve becomes the warm start only
    /// through [`Mpc::applied`]. With `resolve_every: M > 1`, a tick less than `M` ticks after
    /// the kept solution's takes that plan's command of its tick and solves nothing.
    pub fn solve(
        &self,
        st: &mut MpcState,
        reference: &Reference,
        k: usize,
        estimate: &Pose,
        u_hat: Wheels,
    ) -> Option<Wheels> {
        let m = self.cfg.resolve_every;
        if m > 1 {
            let age = k.checked_sub(st.plan_tick).filter(|a| *a < m);
            if let Some(c) = age.and_then(|a| st.commands.get(a)) {
                st.fresh = false;
                return Some(Wheels::new(c[0], c[1]).clip(self.umax));
            }
        }
        st.solves += 1;
        st.fresh = false;
        let n = self.cfg.horizon;
        let nb = self.cfg.block;
        // Steps of the QP: blocks of `nb` ticks, each with one command.
        let ns = n / nb;
        let MpcState {
            commands,
            prev,
            candidate,
            candidate_predicted: predicted,
            scratch: s,
            ..
        } = st;
        for v in [
            &mut s.cref,
            &mut s.lo,
            &mut s.hi,
            &mut s.u,
            &mut s.un,
            &mut s.kff,
            &mut s.dc,
        ] {
            v.resize(ns, Vu::zeros());
        }
        s.a.resize(ns, Mzz::zeros());
        s.b.resize(ns, Mzu::zeros());
        s.d.resize(ns, Vz::zeros());
        s.kfb.resize(ns, Muz::zeros());
        s.z.resize(ns + 1, Vz::zeros());
        s.zn.resize(ns + 1, Vz::zeros());
        s.ct.resize(n, Vu::zeros());
        s.wt.resize(n + 1, Vu::zeros());

        // Linearization around the reference: nominal state j = (r_j, w_j) with w_j the
        // reference's wheel speeds, nominal command c*_j the one that takes the motors from w_j
        // to w_{j+1}. The model's ticks of a step at the nominal, over dual numbers, give the
        // affine term (its value against the reference at the step's end) and the Jacobians
        // A_i, B_i (its derivatives; a block's command deviation is one variable held over its
        // ticks).
        let sample = |j: usize| reference.at_tick(k + j);
        let wheel = |j: usize| {
            let q = sample(j);
            let w = wheel_speeds(q.v, q.omega, self.inv_r, self.l);
            Vu::new(w.r, w.l)
        };
        let mut w_j = wheel(0);
        s.wt[0] = w_j;
        for j in 0..n {
            let w_next = wheel(j + 1);
            let c = motor_lag_input(
                Wheels::new(w_j[0], w_j[1]),
                Wheels::new(w_next[0], w_next[1]),
                self.alpha,
                self.beta,
            );
            s.ct[j] = Vu::new(c.r, c.l);
            s.wt[j + 1] = w_next;
            w_j = w_next;
        }
        for i in 0..ns {
            let j0 = i * nb;
            let q = sample(j0);
            let w0 = s.wt[j0];
            let c = s.ct[j0];
            s.cref[i] = c;
            s.lo[i] = Vu::repeat(-self.umax) - c;
            s.hi[i] = Vu::repeat(self.umax) - c;
            let mut st = RobotState {
                pose: Pose::new(D::var(q.x, 0), D::var(q.y, 1), D::var(q.theta, 2)),
                wheels: Wheels::new(D::var(w0[0], 3), D::var(w0[1], 4)),
                in_flight: Default::default(),
                motor_rate: Default::default(),
            };
            let (mut lo, mut hi) = (s.lo[i], s.hi[i]);
            for j in j0..j0 + nb {
                let c = s.ct[j];
                if j > j0 {
                    // Every tick of the block within the bounds ...
                    lo = lo.sup(&(Vu::repeat(-self.umax) - c));
                    hi = hi.inf(&(Vu::repeat(self.umax) - c));
                }
                self.model
                    .predict(&mut st, Wheels::new(D::var(c[0], 5), D::var(c[1], 6)));
            }
            // ... where one held deviation can keep them all (per wheel); else its first
            // tick's (the nominal swings by more than the range within the block; the
            // commands given are clipped at every tick anyway).
            for w in 0..2 {
                if lo[w] <= hi[w] {
                    (s.lo[i][w], s.hi[i][w]) = (lo[w], hi[w]);
                }
            }
            let nx = sample(j0 + nb);
            let w_next = s.wt[j0 + nb];
            let out = [
                st.pose.x,
                st.pose.y,
                st.pose.theta,
                st.wheels.r,
                st.wheels.l,
            ];
            let mut d = Vz::zeros();
            d[0] = out[0].re - nx.x;
            d[1] = out[1].re - nx.y;
            d[2] = wrap_angle(out[2].re - nx.theta);
            d[3] = out[3].re - w_next[0];
            d[4] = out[4].re - w_next[1];
            s.d[i] = d;
            // The deviations' state is (pose, motor outputs, previous command): the model's
            // derivatives fill the first five rows; the previous command becomes c_i.
            let mut a = Mzz::zeros();
            let mut b = Mzu::zeros();
            for (r, o) in out.iter().enumerate() {
                for col in 0..5 {
                    a[(r, col)] = o.eps[col];
                }
                b[(r, 0)] = o.eps[5];
                b[(r, 1)] = o.eps[6];
            }
            b[(5, 0)] = 1.0;
            b[(6, 1)] = 1.0;
            s.a[i] = a;
            s.b[i] = b;
        }
        // Rate term: c_i - c_{i-1} = (c*_i - c*_{i-1}) + u_i - z_i[5..7], with c*_{-1} the
        // command applied at the previous tick (within a block the rate is the nominal's own,
        // a constant).
        let prev = Vu::new(prev[0], prev[1]);
        for i in 0..ns {
            let before = if i == 0 { prev } else { s.ct[i * nb - 1] };
            s.dc[i] = s.cref[i] - before;
        }
        // The error in the path frame: the position weight of each step's end state.
        if let Some(along) = self.cfg.along {
            let (qp, qa) = (self.cfg.position * nb as f64, along * nb as f64);
            s.wp.resize(ns + 1, [0.0; 3]);
            for i in 1..=ns {
                let q = sample(i * nb);
                let (c, sn) = (q.cos_theta, q.sin_theta);
                s.wp[i] = [
                    qp + (qa - qp) * c * c,
                    (qa - qp) * c * sn,
                    qp + (qa - qp) * sn * sn,
                ];
            }
        }
        // The terminal cost: Riccati steps on the last step's linearization, from the kept
        // solve's P (or from the stage's state cost at an episode's first solve).
        if self.cfg.terminal == Terminal::Riccati {
            let (q, r, nn) = self.stage_weights(s.wp.get(ns).copied());
            let (start, steps) = match st.terminal {
                Some(p) => (p, TERMINAL_STEPS),
                None => (q, TERMINAL_FIRST_STEPS),
            };
            let (a, b) = (&s.a[ns - 1], &s.b[ns - 1]);
            s.p = riccati(a, b, &q, &r, &nn, start, steps)?;
        }

        // The start: the estimate against r_0, the encoders against w_0.
        let q0 = sample(0);
        let w0 = wheel(0);
        let mut z0 = Vz::zeros();
        z0[0] = estimate.x - q0.x;
        z0[1] = estimate.y - q0.y;
        z0[2] = wrap_angle(estimate.theta - q0.theta);
        z0[3] = u_hat.r - w0[0];
        z0[4] = u_hat.l - w0[1];
        s.z[0] = z0;
        s.zn[0] = z0;

        // Warm start: the last solution shifted by the ticks it was used for (its last
        // command repeated).
        let shift = m;
        for i in 0..ns {
            let c = commands
                .get(i * nb + shift)
                .or(commands.last())
                .map(|c| Vu::new(c[0], c[1]))
                .unwrap_or(s.cref[i]);
            s.u[i] = (c - s.cref[i]).sup(&s.lo[i]).inf(&s.hi[i]);
        }
        for i in 0..ns {
            s.z[i + 1] = s.a[i] * s.z[i] + s.b[i] * s.u[i] + s.d[i];
        }
        let mut cost = self.cost(s, &s.z, &s.u);
        let mut converged = false;
        let tol = self.cfg.tolerance * self.umax;
        for _ in 0..self.cfg.max_iterations {
            let Some(clamped) = self.backward(s) else {
                break;
            };
            // Forward pass with a backtracking step.
            let mut step = 1.0;
            let mut accepted = false;
            let mut moved = 0.0f64;
            let mut clipped = true;
            for _ in 0..6 {
                (moved, clipped) = self.forward(s, step);
                let c = self.cost(s, &s.zn, &s.un);
                if c.is_finite() && c <= cost + 1e-12 * cost.abs().max(1e-300) {
                    cost = c;
                    accepted = true;
                    break;
                }
                step *= 0.5;
            }
            if !accepted {
                // No descent even with a short step: the iterate is optimal to within
                // rounding, or the pass failed.
                converged = cost.is_finite() && moved <= tol.max(1e-9 * self.umax);
                break;
            }
            std::mem::swap(&mut s.z, &mut s.zn);
            std::mem::swap(&mut s.u, &mut s.un);
            // A full step with no bound active anywhere (none clamped in the backward pass,
            // none clipped in the forward pass) is the exact Newton step of the unconstrained
            // QP, and its solution is feasible: the optimum, without a second pass.
            if moved <= tol || (step == 1.0 && !clamped && !clipped) {
                converged = true;
                break;
            }
        }
        if !converged || !cost.is_finite() {
            return None;
        }
        candidate.clear();
        // Each tick's nominal plus its block's deviation (no division on the path of a tick).
        candidate.extend(
            s.ct.chunks(nb)
                .zip(&s.u)
                .flat_map(|(cs, u)| cs.iter().map(move |c| [c[0] + u[0], c[1] + u[1]])),
        );
        predicted.clear();
        predicted.extend((1..=ns).map(|i| {
            let q = sample(i * nb);
            [q.x + s.z[i][0], q.y + s.z[i][1], q.theta + s.z[i][2]]
        }));
        let c0 = candidate[0];
        st.candidate_tick = k;
        if self.cfg.terminal == Terminal::Riccati {
            st.candidate_terminal = Some(st.scratch.p);
        }
        st.fresh = true;
        Some(Wheels::new(c0[0], c0[1]).clip(self.umax))
    }

    /// The stage cost's quadratic part `z' Q z + u' R u + 2 z' N u` of a step (the weights as
    /// the cost uses them, the rate term's deviation from the nominal's own taken as none),
    /// with the path frame's position weight `wp` when given.
    #[inline(never)]
    pub fn stage_weights(&self, wp: Option<[f64; 3]>) -> (Mzz, Muu, Mzu) {
        let (qp, qt, qu, qd) = self.w();
        let mut q = Mzz::zeros();
        match (self.cfg.along, wp) {
            (Some(_), Some(w)) => {
                q[(0, 0)] = w[0];
                q[(0, 1)] = w[1];
                q[(1, 0)] = w[1];
                q[(1, 1)] = w[2];
            }
            _ => {
                q[(0, 0)] = qp;
                q[(1, 1)] = qp;
            }
        }
        q[(2, 2)] = qt;
        q[(5, 5)] = qd;
        q[(6, 6)] = qd;
        let r = Muu::identity() * (qu + qd);
        let mut nn = Mzu::zeros();
        nn[(5, 0)] = -qd;
        nn[(6, 1)] = -qd;
        (q, r, nn)
    }

    /// The linearization `(A, B)` of the last step of tick `k`'s horizon and the terminal
    /// `P` a solve from scratch would use with `steps` Riccati steps from the stage's state
    /// cost (for checks; the law warm-starts `P` from its previous solve).
    pub fn terminal_at(
        &self,
        reference: &Reference,
        k: usize,
        steps: usize,
    ) -> Option<(Mzz, Mzu, Mzz)> {
        let cfg = MpcConfig {
            terminal: Terminal::None,
            resolve_every: 1,
            ..self.cfg
        };
        let plain = Self { cfg, ..*self };
        let mut st = MpcState::default();
        let z = Pose::new(
            reference.at_tick(k).x,
            reference.at_tick(k).y,
            reference.at_tick(k).theta,
        );
        plain.solve(&mut st, reference, k, &z, Wheels::ZERO);
        let s = &st.scratch;
        let ns = s.a.len();
        let (q, r, nn) = self.stage_weights(s.wp.get(ns).copied());
        let (a, b) = (s.a[ns - 1], s.b[ns - 1]);
        let p = riccati(&a, &b, &q, &r, &nn, q, steps)?;
        Some((a, b, p))
    }

    /// Record the command the robot was given this tick (the rate term's `c_{-1}` next tick)
    /// and, if it came from the latest solve (`solved`), keep that solve as the warm start.
    pub fn applied(&self, st: &mut MpcState, cmd: Wheels, solved: bool) {
        st.prev = [cmd.r, cmd.l];
        if solved && st.fresh {
            std::mem::swap(&mut st.commands, &mut st.candidate);
            std::mem::swap(&mut st.predicted, &mut st.candidate_predicted);
            st.plan_tick = st.candidate_tick;
            if self.cfg.terminal == Terminal::Riccati {
                st.terminal = st.candidate_terminal;
            }
        }
        st.fresh = false;
    }

    /// Weights as used in the cost of a step: `(position, heading, effort / u_max^2,
    /// rate / u_max^2)`, the first three times the ticks of a block (its end state stands for
    /// its ticks' states; its command is held over them), the rate once (within a block the
    /// command does not move from the nominal's own).
    fn w(&self) -> (f64, f64, f64, f64) {
        let u2 = self.umax * self.umax;
        let nb = self.cfg.block as f64;
        (
            self.cfg.position * nb,
            self.cfg.heading * nb,
            self.cfg.effort / u2 * nb,
            self.cfg.rate / u2,
        )
    }

    /// The state cost of the state after step `i` (`z`); the terminal cost for the last.
    #[inline(always)]
    fn state_cost(&self, s: &Scratch, i: usize, last: bool, z: &Vz, qp: f64, qt: f64) -> f64 {
        if last && self.cfg.terminal == Terminal::Riccati {
            return (z.transpose() * s.p * z)[0];
        }
        match self.cfg.along {
            Some(_) => {
                let w = &s.wp[i];
                w[0] * z[0] * z[0]
                    + 2.0 * w[1] * z[0] * z[1]
                    + w[2] * z[1] * z[1]
                    + qt * z[2] * z[2]
            }
            None => qp * (z[0] * z[0] + z[1] * z[1]) + qt * z[2] * z[2],
        }
    }

    /// The gradient and Hessian of [`Mpc::state_cost`] into `lz`, `lzz`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn state_terms(
        &self,
        s: &Scratch,
        i: usize,
        last: bool,
        z: &Vz,
        (qp, qt): (f64, f64),
        lz: &mut Vz,
        lzz: &mut Mzz,
    ) {
        if last && self.cfg.terminal == Terminal::Riccati {
            *lz = (s.p * z) * 2.0;
            *lzz = s.p * 2.0;
            return;
        }
        match self.cfg.along {
            Some(_) => {
                let w = &s.wp[i];
                lz[0] = 2.0 * (w[0] * z[0] + w[1] * z[1]);
                lz[1] = 2.0 * (w[1] * z[0] + w[2] * z[1]);
                lzz[(0, 0)] = 2.0 * w[0];
                lzz[(0, 1)] = 2.0 * w[1];
                lzz[(1, 0)] = 2.0 * w[1];
                lzz[(1, 1)] = 2.0 * w[2];
            }
            None => {
                lz[0] = 2.0 * qp * z[0];
                lz[1] = 2.0 * qp * z[1];
                lzz[(0, 0)] = 2.0 * qp;
                lzz[(1, 1)] = 2.0 * qp;
            }
        }
        lz[2] = 2.0 * qt * z[2];
        lzz[(2, 2)] = 2.0 * qt;
    }

    fn cost(&self, s: &Scratch, z: &[Vz], u: &[Vu]) -> f64 {
        let (qp, qt, qu, qd) = self.w();
        let mut c = 0.0;
        let n = u.len();
        for j in 0..n {
            let zj = &z[j + 1];
            c += self.state_cost(s, j + 1, j + 1 == n, zj, qp, qt);
            let rate = s.dc[j] + u[j] - Vu::new(z[j][5], z[j][6]);
            c += qu * u[j].norm_squared() + qd * rate.norm_squared();
        }
        c
    }

    /// The Riccati backward pass with per-tick box QPs: whether any input was clamped, or
    /// `None` if the pass is not finite.
    fn backward(&self, s: &mut Scratch) -> Option<bool> {
        let mut clamped = false;
        let (qp, qt, qu, qd) = self.w();
        let n = s.u.len();
        // Terminal: the state cost of z_N (or the Riccati terminal cost).
        let zn = &s.z[n];
        let mut vz = Vz::zeros();
        let mut vzz = Mzz::zeros();
        self.state_terms(s, n, true, zn, (qp, qt), &mut vz, &mut vzz);
        for j in (0..n).rev() {
            let (a, b) = (&s.a[j], &s.b[j]);
            let z = &s.z[j];
            let u = &s.u[j];
            let rate = s.dc[j] + u - Vu::new(z[5], z[6]);
            // Stage cost of tick j: its input terms, and the state cost of z_j (j >= 1).
            let mut lz = Vz::zeros();
            let mut lzz = Mzz::zeros();
            if j > 0 {
                self.state_terms(s, j, false, z, (qp, qt), &mut lz, &mut lzz);
            }
            lz[5] = -2.0 * qd * rate[0];
            lz[6] = -2.0 * qd * rate[1];
            lzz[(5, 5)] += 2.0 * qd;
            lzz[(6, 6)] += 2.0 * qd;
            let lu = u * (2.0 * qu) + rate * (2.0 * qd);
            let luu = Muu::identity() * (2.0 * (qu + qd));
            let mut luz = Muz::zeros();
            luz[(0, 5)] = -2.0 * qd;
            luz[(1, 6)] = -2.0 * qd;

            let vzz_a = vzz * a;
            let vzz_b = vzz * b;
            let qz = lz + a.transpose() * vz;
            let qu_ = lu + b.transpose() * vz;
            let qzz = lzz + a.transpose() * vzz_a;
            let quu = luu + b.transpose() * vzz_b;
            let quz = luz + b.transpose() * vzz_a;

            let (k, free) = box_qp(&quu, &qu_, &(s.lo[j] - u), &(s.hi[j] - u));
            clamped |= free != [true, true];
            let mut kk = Muz::zeros();
            match free {
                [true, true] => {
                    let inv = quu.try_inverse()?;
                    kk = -(inv * quz);
                }
                [true, false] | [false, true] => {
                    let i = usize::from(free[1]);
                    let row = -(quz.row(i) / quu[(i, i)]);
                    kk.set_row(i, &row);
                }
                [false, false] => {}
            }
            s.kff[j] = k;
            s.kfb[j] = kk;
            let kt = kk.transpose();
            vz = qz + kt * (quu * k) + kt * qu_ + quz.transpose() * k;
            vzz = qzz + kt * quu * kk + kt * quz + quz.transpose() * kk;
            vzz = (vzz + vzz.transpose()) * 0.5;
        }
        vz.iter().all(|v| v.is_finite()).then_some(clamped)
    }

    /// The forward pass with `step` on the feedforward; returns the largest command change
    /// and whether any command was clipped to its bounds.
    fn forward(&self, s: &mut Scratch, step: f64) -> (f64, bool) {
        let n = s.u.len();
        let mut moved = 0.0f64;
        let mut clipped = false;
        for j in 0..n {
            let dz = s.zn[j] - s.z[j];
            let raw = s.u[j] + s.kff[j] * step + s.kfb[j] * dz;
            let un = raw.sup(&s.lo[j]).inf(&s.hi[j]);
            clipped |= un != raw;
            moved = moved.max((un - s.u[j]).amax());
            s.un[j] = un;
            s.zn[j + 1] = s.a[j] * s.zn[j] + s.b[j] * un + s.d[j];
        }
        (moved, clipped)
    }
}

/// One step of the discrete Riccati recursion of `z+ = A z + B u` with the stage cost
/// `z' Q z + u' R u + 2 z' N u`:
/// `P+ = Q + A' P A - (A' P B + N) (R + B' P B)^-1 (B' P A + N')` (symmetrized); `None` if
/// `R + B' P B` is singular.
pub fn riccati_step(a: &Mzz, b: &Mzu, q: &Mzz, r: &Muu, n: &Mzu, p: &Mzz) -> Option<Mzz> {
    let pb = p * b;
    let s = r + b.transpose() * pb;
    let m = a.transpose() * pb + n;
    let inv = s.try_inverse()?;
    let next = q + a.transpose() * p * a - m * inv * m.transpose();
    Some((next + next.transpose()) * 0.5)
}

/// Up to `steps` Riccati steps from `p` ([`riccati_step`]), stopping once no entry moves by
/// more than `1e-12` of the largest: the DARE's solution when the steps converge, else the
/// cost-to-go of `steps` more steps of the model; `None` if a step is singular or not finite.
#[inline(never)]
pub fn riccati(
    a: &Mzz,
    b: &Mzu,
    q: &Mzz,
    r: &Muu,
    n: &Mzu,
    mut p: Mzz,
    steps: usize,
) -> Option<Mzz> {
    for _ in 0..steps {
        let next = riccati_step(a, b, q, r, n, &p)?;
        let moved = (next - p).amax();
        p = next;
        if moved <= 1e-12 * p.amax() {
            break;
        }
    }
    p.iter().all(|v| v.is_finite()).then_some(p)
}

/// `min 1/2 x' H x + g' x` subject to `lo <= x <= hi` in two variables, exactly: the interior
/// minimum if feasible, else the best of the four edges (each a clipped 1-D minimum). Returns
/// the minimizer and which coordinates are free (strictly inside their bounds).
fn box_qp(h: &Muu, g: &Vu, lo: &Vu, hi: &Vu) -> (Vu, [bool; 2]) {
    let f = |x: &Vu| 0.5 * (x.transpose() * h * x)[0] + g.dot(x);
    let det = h[(0, 0)] * h[(1, 1)] - h[(0, 1)] * h[(1, 0)];
    if det > 0.0 {
        let x = Vu::new(
            (-g[0] * h[(1, 1)] + g[1] * h[(0, 1)]) / det,
            (-g[1] * h[(0, 0)] + g[0] * h[(1, 0)]) / det,
        );
        if (0..2).all(|i| lo[i] < x[i] && x[i] < hi[i]) {
            return (x, [true, true]);
        }
    }
    let mut best = (
        Vu::new(lo[0].max(0.0).min(hi[0]), lo[1].max(0.0).min(hi[1])),
        f64::INFINITY,
    );
    for fixed in 0..2 {
        let other = 1 - fixed;
        for bound in [lo[fixed], hi[fixed]] {
            let mut x = Vu::zeros();
            x[fixed] = bound;
            let hoo = h[(other, other)];
            let t = if hoo > 0.0 {
                -(g[other] + h[(other, fixed)] * bound) / hoo
            } else {
                0.0
            };
            x[other] = t.clamp(lo[other], hi[other]);
            let v = f(&x);
            if v < best.1 {
                best = (x, v);
            }
        }
    }
    let x = best.0;
    (
        x,
        [lo[0] < x[0] && x[0] < hi[0], lo[1] < x[1] && x[1] < hi[1]],
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_box_qp_is_exact_in_two_variables() {
        let h = Muu::new(2.0, 0.5, 0.5, 1.0);
        let g = Vu::new(-2.0, 1.0);
        // Brute force over a fine grid of the box.
        for (lo, hi) in [
            (Vu::new(-10.0, -10.0), Vu::new(10.0, 10.0)),
            (Vu::new(-0.1, -0.2), Vu::new(0.3, 0.1)),
            (Vu::new(1.5, -3.0), Vu::new(2.0, -2.0)),
        ] {
            let (x, _) = box_qp(&h, &g, &lo, &hi);
            let f = |x: &Vu| 0.5 * (x.transpose() * h * x)[0] + g.dot(x);
            let mut best = f64::INFINITY;
            for i in 0..=400 {
                for j in 0..=400 {
                    let y = Vu::new(
                        lo[0] + (hi[0] - lo[0]) * i as f64 / 400.0,
                        lo[1] + (hi[1] - lo[1]) * j as f64 / 400.0,
                    );
                    best = best.min(f(&y));
                }
            }
            assert!(f(&x) <= best + 1e-9, "{x:?}: {} vs {best}", f(&x));
            assert!((0..2).all(|i| lo[i] <= x[i] && x[i] <= hi[i]));
        }
    }
}

"""What a robot runs: the filter, the reference and the control law (or a trained policy),
stepped on the robot's own sensor readings. The equations live in the Rust core
(``src/onboard.rs``); this class resolves the problem and the policy and calls it."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

import diffsim_env._core as _core
from diffsim_env.problem import ProblemLike, load_problem

#: Numbers as the core takes them: a sequence (tuple, list) or a 1-D array.
Reals = Sequence[float] | np.ndarray


def _core_property(name: str, doc: str) -> property:
    """A read-only attribute of the Rust core's, with its documentation."""
    return property(lambda self: getattr(self._core, name), doc=doc)


class OnboardError(ValueError):
    """A problem or a policy that cannot run on board, named with what does not fit."""


class Onboard:
    """The onboard stack of one problem: what a robot runs each tick.

    Args:
        problem: a bundled name, a YAML path (an active loop's ``tuned.yaml``, an experiment
            file), a dict or a :class:`~diffsim_env.Problem`. A problem with ``randomize:`` is
            refused (a robot runs one task): draw one with ``problem.episode(seed)``.
        policy: a trained model to drive with (a ``diffsim train`` output folder or its
            ``model.zip``, or a bundled model's name such as ``"ppo_residual"``), with its
            ``config.yaml`` and ``vecnormalize.pkl`` beside it. It observes as its training
            environment did, normalized as in training, and its deterministic action is
            mapped as there (gain adjustments held for ``decision_ticks``, wheel commands,
            residuals on either law).
        log: keep every step's record for :meth:`log`.

    At tick ``k`` (``t = k dt``) :meth:`step` takes that tick's readings, the encoder speeds
    (the motor outputs over the last tick) and a pose measurement or ``None``, updates the
    filter, takes the reference sample of ``t`` and returns the law's wheel command. Fed a
    :class:`~diffsim_env.Simulator`'s logged readings (``ur_hat, ul_hat, meas_x, meas_y,
    meas_theta``), it returns that simulator's ``ur_cmd, ul_cmd`` bit for bit.

    Example::

        board = Onboard("feasible")
        while not board.done:
            encoders, pose = (0.0, 0.0), (0.0, 0.0, 0.0)    # read the robot's sensors here
            ur, ul = board.step(encoders, pose)              # send (ur, ul) to the motors
    """

    def __init__(self, problem: ProblemLike, policy: str | Path | None = None, *, log: bool = True):
        self.problem = load_problem(problem)
        if self.problem.randomized:
            raise OnboardError(
                "problem: it has a randomize: section and a robot runs one task; draw one "
                "first (problem.episode(seed))"
            )
        self.policy = None if policy is None else _load_policy(policy)
        self._open_tick = False
        if self.policy is None:
            self._core = _core.Onboard(self.problem, log=log)
        else:
            kind, settings = self.policy.core_args
            _check_fit(self.policy, self.problem)
            self._core = _core.Onboard(self.problem, kind, log=log, **settings)
            if self._core.obs_dim != self.policy.obs_dim:
                raise OnboardError(
                    f"policy: it observes {self.policy.obs_dim} numbers, its environment "
                    f"({self.policy.env_id}) gives {self._core.obs_dim}"
                )

    def step(
        self,
        encoders: Reals,
        measurement: Reals | None = None,
        wheel_cmd: Reals | None = None,
        residual: bool = False,
    ) -> tuple[float, float]:
        """One tick: ``encoders=(ur_hat, ul_hat)`` in rad/s, ``measurement=(x, y, theta)``
        or ``None`` (no pose this tick: the filter predicts only); returns ``(ur_cmd,
        ul_cmd)`` in rad/s, clipped to the wheel limit. ``wheel_cmd=(u_r, u_l)`` replaces the
        law (or, with ``residual=True``, is added to it), as in
        :meth:`Simulator.tick <diffsim_env.Simulator.tick>`; not with a policy.

        A NaN or infinite reading, a wrong shape or type is a ``ValueError``/``TypeError``
        naming the argument, and nothing is commanded; a step after the last tick
        (:attr:`done`) is refused with a ``RuntimeError`` (hold the motors at zero then)."""
        if self.policy is None:
            return self._core.step(encoders, measurement, wheel_cmd, residual)
        if wheel_cmd is not None or residual:
            raise ValueError("wheel_cmd: a policy commands this Onboard; give no wheel_cmd")
        core = self._core
        if self._open_tick:
            raise RuntimeError(
                f"the policy failed at tick {core.k}; nothing was commanded since: reset() first"
            )
        core.sense(encoders, measurement)
        if core.decision_due:
            self._open_tick = True  # until the policy has acted
            core.set_action(self.policy.act(core.observation()))
            self._open_tick = False
        return core.act()

    def reset(self) -> None:
        """Back to tick 0: the filter, the law and the log; the gains stay as set
        (:meth:`set_gains`). With a policy, its held action too, and the gains go back to the
        problem's (its environment starts each episode with them)."""
        self._core.reset()
        self._open_tick = False

    def set_gains(self, gains: Sequence[float]) -> None:
        """Use other gains ``[kx, ky, ktheta, kp_r, kp_l, ki_r, ki_l]`` from the next tick on
        (kept by :meth:`reset`); refused with a policy, which drives with its environment's
        gains."""
        self._core.set_gains(gains)

    def set_knobs(self, values: Sequence[float]) -> None:
        """Use other values of the law's knobs (:attr:`knobs`: the geometric law's seven gains,
        MPC's four weights) from the next tick on (kept by :meth:`reset`); refused with a
        policy."""
        self._core.set_knobs(values)

    def log(self) -> dict[str, np.ndarray]:
        """Every step so far: a dict of 1-D float64 arrays, the columns of
        :func:`diffsim_env._core.onboard_signals` (``t, ur_cmd, ul_cmd, ur_hat, ul_hat,
        meas_x, meas_y, meas_theta`` and the onboard signals; ``meas_*`` NaN on a tick
        without a measurement). ``diffsim identify`` reads it as a robot's log."""
        return self._core.log()

    done = _core_property("done", "Whether every tick of the problem has been stepped.")
    k = _core_property("k", "The tick the next step takes.")
    t = _core_property("t", "The time of the next step, ``k dt`` (s).")
    estimate = _core_property(
        "estimate", "The pose the law used at the last step (the start estimate before the first)."
    )
    covariance = _core_property(
        "covariance", "The filter's 3x3 covariance (NaN for dead reckoning)."
    )
    reference = _core_property("reference", "The reference sample of the next step.")
    gains = _core_property("gains", "The gains the law uses.")
    prediction = _core_property(
        "prediction",
        "The law's predicted poses after 1..N ticks (MPC; empty ``(0, 3)`` otherwise).",
    )

    @property
    def n_ticks(self) -> int:
        """The problem's ticks, ``round(sim_time / time_step) + 1``."""
        return self.problem.n_ticks

    knobs = _core_property(
        "knobs",
        "The law's knobs now: ``key``, ``field``, ``names`` and ``values`` (the gains as set, or "
        "MPC's weights).",
    )


class _Policy:
    """A trained model as it acts on board: deterministic, its observations normalized as in
    training, with its environment's kind and settings."""

    def __init__(self, path: Path, cfg: dict[str, Any]):
        from diffsim_env.evaluate import EvaluationError, load_policy

        self.path = path
        self.env_id = str(cfg["env_id"])
        self.env_kwargs = dict(cfg.get("env_kwargs") or {})
        try:
            policy = load_policy(path, cfg)
        except EvaluationError as e:
            raise OnboardError(str(e).replace("--model: ", "policy: ", 1)) from None
        self.act = policy.act
        self.obs_dim = int(np.prod(policy.model.observation_space.shape))
        from diffsim_env.envs import make_env

        try:
            env = make_env(self.env_id, **self.env_kwargs)
        except ValueError as e:
            raise OnboardError(f"policy: its config.yaml's {e}") from None
        self.core_args = env._core_args
        self.env_problem = env.problem
        env.close()


def _load_policy(policy: str | Path) -> _Policy:
    from diffsim_env.evaluate import EvaluationError, load_run

    if not isinstance(policy, str | Path):
        raise TypeError(
            f"policy: expected a model's path or a bundled model's name, got {type(policy).__name__}"
        )
    try:
        path, cfg = load_run(policy)
    except EvaluationError as e:
        raise OnboardError(str(e).replace("--model: ", "policy: ", 1)) from None
    return _Policy(path, cfg)


def _check_fit(policy: _Policy, problem: Any) -> None:
    """Refuse a problem the policy was not trained for: another law, time step or wheel
    limit (its observations and actions would mean something else)."""
    trained = policy.env_problem
    for what, mine, theirs in (
        ("controller.type", problem.controller_type, trained.controller_type),
        ("time_step", problem.dt, trained.dt),
        ("robot.max_wheel_speed", problem.max_wheel_speed, trained.max_wheel_speed),
    ):
        if mine != theirs:
            raise OnboardError(
                f"problem: its {what} is {mine}, the policy's environment ({policy.env_id} on "
                f"{policy.env_kwargs.get('problem', 'empty')!r}, {policy.path}) has {theirs}"
            )

"""Tracking with wheel commands."""

from __future__ import annotations

from typing import Any

from diffsim_env._args import boolean
from diffsim_env.envs._base import NOT_TAKEN, DiffDriveBaseEnv
from diffsim_env.envs._base import settings as _settings
from diffsim_env.problem import ProblemLike


class DiffDriveWheelsEnv(DiffDriveBaseEnv):
    """Follow the planned reference by commanding the wheels.

    ## Description

    A differential-drive robot (wheel saturation, motor lag, random slip) must follow the
    reference trajectory of a problem: a quintic spline through waypoints with S-curve time
    scaling. The agent sees what the robot knows (its EKF or dead-reckoning estimate, its
    encoders, the plan) and commands the two wheels every tick.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``, clipped:

    | Num | Action | Unit |
    |-----|--------|------|
    | 0 | right wheel speed / ``max_wheel_speed`` | - |
    | 1 | left wheel speed / ``max_wheel_speed`` | - |

    With ``residual=False`` the scaled action replaces the problem's controller. With
    ``residual=True`` the action times ``residual_scale * max_wheel_speed`` (default 0.25: a
    correction, not a second controller) is added to the controller's command, so action 0 is
    exactly the default controller.

    ## Observation Space

    ``Box(float32)`` of 9 + 2 L columns (L lookahead points, 3 by default: 15 columns; with
    ``residual=True`` two more, 17).
    ``e`` is the estimate the controller uses at the next tick (the estimator's update for that
    tick runs before the observation), ``r`` the reference of that tick:

    | Num | Observation | Unit |
    |-----|-------------|------|
    | 0 | x_e: ``r - e`` along the robot's heading | m |
    | 1 | y_e: ``r - e`` to the robot's left | m |
    | 2 | sin of the heading error ``wrap(theta_r - theta_e)`` | - |
    | 3 | cos of the heading error | - |
    | 4 | reference speed v_r | m/s |
    | 5 | reference turn rate omega_r | rad/s |
    | 6 | right encoder speed / ``max_wheel_speed`` (of the last motor output) | - |
    | 7 | left encoder speed / ``max_wheel_speed`` | - |
    | 8 + 2i, 9 + 2i | reference point ``lookahead[i]`` ticks ahead, in the robot frame | m |
    | 8 + 2L | fraction of the episode left | - |
    | 9 + 2L, 10 + 2L | ``residual=True`` only: the controller's command of this tick, right and left, / ``max_wheel_speed`` (what the action is added to) | - |

    ## Rewards

    ``-reward_scale * sum_k c_k - action_penalty * |a - a_prev|^2`` over the step's ticks,
    with ``c_k = |p_k - r_{k+1}|^2 + wrap(theta_k - theta_{r,k+1})^2`` the core's per-tick
    tracking cost: the true pose after tick ``k`` (time ``(k+1) dt``) against the reference of
    the same time, row ``min(k+1, last)`` (``tracking_cost_legacy`` pairs it with row ``k``,
    one tick older, as the established implementation does). A step that
    ends in a collision also pays ``collision_penalty + reward_scale * c_last * ticks_left``:
    the ticks it skips are charged at the collision tick's cost, so crashing never pays.
    With ``baseline_reward=True`` each tick pays ``c_k - b_k`` instead of ``c_k``, ``b_k`` the
    cost of the same tick under the problem's own controller on the same task and the same
    random numbers (run at reset); a skipped tick pays ``max(c_last, b_k) - b_k``.

    ## Starting State

    The problem's ``start`` pose at rest (its heading drawn from the episode's seed with a
    ``randomize: start_heading`` range); the estimator at ``estimator.start``.

    ## Episode End

    Termination: the robot's disc (radius ``base_diameter / 2``) touches an obstacle or
    leaves the bounds. Truncation: ``sim_time`` is over (``round(sim_time / time_step) + 1``
    ticks). The final ``info`` holds the episode metrics ``tracking_cost``, ``rms_pos``,
    ``rms_heading``, ``final_error``, ``collided``, ``tracking_cost_legacy``, ``ticks`` and
    ``mpc_fallbacks`` (ticks where MPC fell back to the geometric law; 0 for it).

    ## Arguments

    ```python
    gymnasium.make("diffsim_env:DiffDriveWheels-v0", problem="empty", residual=False,
                   decision_ticks=1, reward_scale=1.0, action_penalty=0.0,
                   collision_penalty=10.0, lookahead=(10, 25, 50), residual_scale=0.25,
                   baseline_reward=False, randomize=None, render_mode=None)
    ```

    - ``problem``: a bundled problem name (``diffsim_env.bundled_problems()``), a YAML path,
      a dict or a ``Problem``.
    - ``residual``: add the action to the controller instead of replacing it.
    - ``residual_scale``: with ``residual=True``, the correction at ``|a| = 1`` as a fraction
      of ``max_wheel_speed``, in ``(0, 1]`` (default 0.25).
    - ``decision_ticks``: ticks each action is held for (default 1).
    - ``reward_scale`` (default 1), ``action_penalty`` (0), ``collision_penalty`` (10),
      ``baseline_reward`` (``False``): see Rewards.
    - ``lookahead``: tick offsets of the reference points in the observation (default
      ``(10, 25, 50)``).
    - ``randomize``: override the problem's ``randomize:`` section (task and domain
      randomization applied at every reset from the episode's seed): ``False`` turns it off,
      a dict is merged over it (see ``diffsim_env.with_randomize``); e.g.
      ``problem="random_tracks"`` draws a new track, robot and noise level every episode.
    - ``render_mode``: ``"rgb_array"`` (frames of the top view) or ``"human"`` (a window).

    ``reset(seed=s)`` runs the episode of seed ``s`` bit for bit (the same as
    ``diffsim_env.Simulator(problem, seed=s)``); ``reset()`` continues the seed's sequence.
    """

    def __init__(
        self,
        problem: ProblemLike = "empty",
        residual: bool = False,
        *,
        randomize: bool | dict[str, Any] | None = None,
        render_mode: str | None = None,
        **settings: Any,
    ):
        """Arguments as in the class docstring; ``settings`` are those of ``SETTINGS`` but the
        gain bounds."""
        self.residual = boolean("residual", residual)
        super().__init__(
            "residual" if self.residual else "wheels",
            problem=problem,
            randomize=randomize,
            render_mode=render_mode,
            **_settings(type(self).__name__, settings, exclude=NOT_TAKEN["wheels"]),
        )

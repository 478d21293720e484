"""Gain scheduling: the agent retunes the controller while it drives."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from diffsim_env.envs._base import NOT_TAKEN, DiffDriveBaseEnv
from diffsim_env.envs._base import settings as _settings
from diffsim_env.problem import ProblemLike


class DiffDriveGainsEnv(DiffDriveBaseEnv):
    """Follow the planned reference by scheduling the controller's seven gains.

    ## Description

    The problem's geometric pose controller with wheel-speed PI loops drives the robot; every
    ``decision_ticks`` ticks the agent sets its gains ``[kx, ky, ktheta, kp_r, kp_l, ki_r,
    ki_l]`` from what the robot knows (estimate, encoders, plan, the current gains).

    ## Action Space

    ``Box(-1, 1, (7,), float32)``, clipped. Component ``i`` maps onto gain ``i`` on a log
    scale on either side of ``g0[i]`` (the problem's gain):

    | action ``a`` | gain |
    |---|---|
    | ``-1`` | ``gain_low[i]`` |
    | ``-1 < a < 0`` | ``g0 * (gain_low / g0) ** (-a)`` |
    | ``0`` | ``g0[i]``, exactly |
    | ``0 < a < 1`` | ``g0 * (gain_high / g0) ** a`` |
    | ``+1`` | ``gain_high[i]`` |

    so equal steps in ``a`` are equal factors (a side whose bound or ``g0`` is 0 maps
    linearly). Default bounds: ``gain_low = g0 / 16``, ``gain_high = 16 g0`` (``[0, 1]`` for a
    gain given as 0): on ``random_tracks`` (``ktheta = 3``) the range reaches 48, beyond the
    tuner's best 30; on ``random_tracks_tuned`` it is centered on the tuned gains.

    ## Observation Space

    ``Box(float32)`` of 16 + 2 L columns (L lookahead points, 3 by default: 22 columns): the
    15 columns of ``DiffDriveWheels-v0`` (tracking error in the robot frame, heading error as
    sin and cos, reference speed and turn rate, encoder speeds, lookahead points, fraction of
    time left), then

    | Num | Observation | Unit |
    |-----|-------------|------|
    | 9 + 2L + i | gain ``i`` as the action that sets it (the inverse of the map above) | - |

    ## Rewards

    ``-reward_scale * sum_k c_k - action_penalty * |a - a_prev|^2`` over the step's ticks,
    with ``c_k = |p_k - r_{k+1}|^2 + wrap(theta_k - theta_{r,k+1})^2`` the core's per-tick
    tracking cost (the pose after tick ``k`` against the reference of the same time; see
    ``DiffDriveWheels-v0``). A step that ends in a collision also pays
    ``collision_penalty + reward_scale * c_last * ticks_left``. With ``baseline_reward=True``
    each tick pays its cost minus the problem's own controller's on the same task and random
    numbers (see ``DiffDriveWheels-v0``).

    ## Starting State

    The problem's ``start`` pose at rest with the problem's gains.

    ## Episode End

    Termination: collision with an obstacle or the bounds. Truncation: ``sim_time`` is over.
    The final ``info`` holds ``tracking_cost``, ``rms_pos``, ``rms_heading``,
    ``final_error``, ``collided``, ``tracking_cost_legacy``, ``ticks`` and ``mpc_fallbacks``
    (always 0 here: the gain environment runs the geometric law).

    ## Arguments

    ```python
    gymnasium.make("diffsim_env:DiffDriveGains-v0", problem="empty", decision_ticks=10,
                   gain_low=None, gain_high=None, reward_scale=1.0, action_penalty=0.0,
                   collision_penalty=10.0, lookahead=(10, 25, 50), baseline_reward=False,
                   randomize=None, render_mode=None)
    ```

    - ``problem``: a bundled problem name, a YAML path, a dict or a ``Problem``.
    - ``decision_ticks``: ticks per step (default 10; the gains are held between decisions).
    - ``gain_low``, ``gain_high``: seven bounds each; they must contain the problem's gains.
    - ``reward_scale``, ``action_penalty``, ``collision_penalty``, ``baseline_reward``
      (see Rewards), ``lookahead``, ``randomize``, ``render_mode``: as for
      ``DiffDriveWheels-v0``, with the same defaults.

    An action of all zeros reproduces ``diffsim_env.Simulator(problem, seed=s).run()``
    exactly for ``reset(seed=s)`` (up to a collision, where the env ends the episode and the
    simulator drives on).
    """

    def __init__(
        self,
        problem: ProblemLike = "empty",
        *,
        randomize: bool | dict[str, Any] | None = None,
        render_mode: str | None = None,
        **settings: Any,
    ):
        """Arguments as in the class docstring; ``settings`` are those of ``SETTINGS`` but
        ``residual_scale``."""
        super().__init__(
            "gains",
            problem=problem,
            randomize=randomize,
            render_mode=render_mode,
            **_settings(type(self).__name__, settings, exclude=NOT_TAKEN["gains"]),
        )

    @property
    def gain_bounds(self) -> tuple[list[float], list[float]]:
        """``(gain_low, gain_high)``."""
        return list(self._core.gain_low), list(self._core.gain_high)

    def gains_for(self, action: Sequence[float]) -> list[float]:
        """The gains an action maps to."""
        return list(self._core.gains_for(action))

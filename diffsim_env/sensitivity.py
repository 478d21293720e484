"""Exact derivatives of a simulation (forward-mode dual numbers in the Rust core)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

import diffsim_env._core as _core
from diffsim_env.problem import ProblemLike, load_problem

#: Every parameter ``sensitivities`` differentiates with respect to (defined in the core).
PARAMETERS: tuple[str, ...] = tuple(_core.sensitivity_parameters())


def sensitivities(
    problem: ProblemLike,
    params: Sequence[str],
    seeds: Sequence[int] | np.ndarray,
    gains: Sequence[float] | None = None,
    trajectories: bool = False,
) -> dict[str, Any]:
    """Values and exact Jacobians of every episode metric with respect to ``params``.

    Each seed's episode runs once over dual numbers (the same Rust code as the simulator, its
    values bit for bit those of ``Simulator(problem, seed).run()``), with the random draws held
    fixed: slip and noise levels enter as ``eps = s * xi`` and ``n = sigma * z``.

    Args:
        problem: a bundled name, a YAML path, a dict or a :class:`Problem`.
        params: names from :data:`PARAMETERS` (gains also as ``controller.gains.kx``).
        seeds: episode seeds, shape ``(S,)``.
        gains: seven gains instead of the problem's.
        trajectories: also the true pose after every tick and its Jacobian.

    Returns:
        ``params``, ``metric_names`` (tracking_cost, rms_pos, rms_heading, final_error,
        tracking_cost_legacy: the order of the core's ``SENS_METRICS``, new ones appended),
        ``metrics`` ``(S, 5)``, ``metrics_jac`` ``(S, 5, P)``, ``collided`` ``(S,)``; with
        ``trajectories`` also the true pose after every tick ``poses`` ``(S, T, 3)`` with
        ``poses_jac`` ``(S, T, 3, P)``, the estimate the controller used ``estimates`` with
        ``estimates_jac`` (same shapes), and ``ticks`` ``(S,)`` (rows past an episode's end
        are NaN).
    """
    if isinstance(params, str):
        raise TypeError("params: expected a list of parameter names, got a str")
    seeds_arr = np.asarray(seeds)
    if seeds_arr.ndim != 1 or not np.issubdtype(seeds_arr.dtype, np.integer):
        raise ValueError(
            f"seeds: expected a 1-D array of integers, got {seeds_arr.dtype} {seeds_arr.shape}"
        )
    if (seeds_arr < 0).any():
        raise ValueError("seeds: must be >= 0")
    return _core.sensitivities(
        load_problem(problem),
        list(params),
        np.ascontiguousarray(seeds_arr, dtype=np.uint64),
        None if gains is None else [float(g) for g in gains],
        bool(trajectories),
    )

"""Type stubs of the Rust extension ``diffsim_env._core``."""

from collections.abc import Sequence
from os import PathLike
from typing import Any

import numpy as np
import numpy.typing as npt

__version__: str

def signals() -> list[str]:
    """Names of the logged signals, in log order."""

def gain_names() -> list[str]:
    """Names of the seven controller gains, in list order."""

def mpc_weight_names() -> list[str]:
    """Names of MPC's four weights, in list order."""

def metric_names() -> list[str]:
    """Names of the episode metrics."""

def batch_rollout(
    problem: Problem,
    gains: npt.NDArray[np.float64],
    seeds: npt.NDArray[np.uint64],
    threads: int | None = None,
) -> npt.NDArray[np.float64]:
    """(M, R, 7) metrics of every gain row and seed; use diffsim_env.batch_rollout."""

class Problem:
    """A validated problem with its planned reference."""

    @staticmethod
    def from_yaml(text: str) -> Problem: ...
    @staticmethod
    def from_file(path: str | PathLike[str]) -> Problem: ...
    @staticmethod
    def from_dict(obj: dict[str, Any]) -> Problem: ...
    def to_dict(self) -> dict[str, Any]: ...
    def to_yaml(self) -> str: ...
    def with_gains(self, gains: Sequence[float]) -> Problem: ...
    def with_mpc_weights(self, weights: Sequence[float]) -> Problem: ...
    @property
    def controller_type(self) -> str: ...
    @property
    def mpc_weights(self) -> list[float] | None: ...
    def episode(self, seed: int) -> Problem: ...
    def reference(self) -> dict[str, npt.NDArray[np.float64]]: ...
    def feasibility(self) -> dict[str, float | bool]: ...
    @property
    def randomized(self) -> bool: ...
    @property
    def n_ticks(self) -> int: ...
    @property
    def dt(self) -> float: ...
    @property
    def sim_time(self) -> float: ...
    @property
    def gains(self) -> list[float]: ...
    @property
    def max_wheel_speed(self) -> float: ...
    @property
    def robot_radius(self) -> float: ...

class Sim:
    """One simulation; wrapped by :class:`diffsim_env.Simulator`."""

    def __init__(self, problem: Problem, seed: int | None = None, log: bool = True) -> None: ...
    def reset(self, seed: int | None = None) -> None: ...
    def tick(
        self, wheel_cmd: Sequence[float] | None = None, residual: bool = False
    ) -> dict[str, float]: ...
    def run(self) -> dict[str, Any]: ...
    def set_gains(self, gains: Sequence[float]) -> None: ...
    @property
    def mpc_prediction(self) -> npt.NDArray[np.float64]: ...
    def log(self) -> dict[str, npt.NDArray[np.float64]]: ...
    def metrics(self) -> dict[str, Any]: ...
    @property
    def t(self) -> float: ...
    @property
    def k(self) -> int: ...
    @property
    def done(self) -> bool: ...
    @property
    def seed(self) -> int: ...
    @property
    def n_ticks(self) -> int: ...
    @property
    def pose(self) -> tuple[float, float, float]: ...
    @property
    def estimate(self) -> tuple[float, float, float]: ...
    @property
    def gains(self) -> list[float]: ...
    @property
    def reference(self) -> dict[str, float]: ...
    @property
    def problem(self) -> Problem: ...

#: ``(base_seed, episode, actions, log_from)`` of an environment (see ``EnvCore.history``).
History = tuple[int, int, list[float], int | None]

class EnvCore:
    """Actions, observations and rewards of one environment."""

    def __init__(
        self,
        problem: Problem,
        kind: str,
        decision_ticks: int | None = None,
        reward_scale: float = 1.0,
        action_penalty: float = 0.0,
        collision_penalty: float = 10.0,
        lookahead: Sequence[int] | None = None,
        gain_low: Sequence[float] | None = None,
        gain_high: Sequence[float] | None = None,
        residual_scale: float | None = None,
        baseline_reward: bool | None = None,
    ) -> None: ...
    def reset(self, seed: int | None = None) -> npt.NDArray[np.float32]: ...
    def step(self, action: Any) -> tuple[npt.NDArray[np.float32], float, bool, bool]: ...
    def metrics(self) -> dict[str, Any]: ...
    def enable_log(self) -> None: ...
    def log(self) -> dict[str, npt.NDArray[np.float64]]: ...
    def gains_for(self, action: Any) -> list[float]: ...
    def history(self) -> tuple[bool, History]:
        """``(seeded, (base_seed, episode, actions, log_from))``: what ``replay`` needs."""
    def replay(self, state: tuple[bool, History]) -> None:
        """Rebuild the state of a ``history()`` by replaying it (bit for bit)."""
    @property
    def obs_dim(self) -> int: ...
    @property
    def action_dim(self) -> int: ...
    @property
    def decision_ticks(self) -> int: ...
    @property
    def lookahead(self) -> list[int]: ...
    @property
    def gain_low(self) -> list[float]: ...
    @property
    def gain_high(self) -> list[float]: ...
    @property
    def gains(self) -> list[float]: ...
    @property
    def k(self) -> int: ...
    @property
    def pose(self) -> tuple[float, float, float]: ...
    @property
    def estimate(self) -> tuple[float, float, float]: ...
    @property
    def over(self) -> bool: ...
    @property
    def episode_seed(self) -> int: ...
    @property
    def problem(self) -> Problem: ...

class BatchCore:
    """N environments stepped together in Rust, writing into caller-owned arrays."""

    def __init__(
        self,
        problem: Problem,
        kind: str,
        num_envs: int,
        autoreset_mode: str = "NextStep",
        decision_ticks: int | None = None,
        reward_scale: float = 1.0,
        action_penalty: float = 0.0,
        collision_penalty: float = 10.0,
        lookahead: Sequence[int] | None = None,
        gain_low: Sequence[float] | None = None,
        gain_high: Sequence[float] | None = None,
        residual_scale: float | None = None,
        baseline_reward: bool | None = None,
    ) -> None: ...
    def reset(
        self,
        obs: npt.NDArray[np.float32],
        seeds: npt.NDArray[np.uint64] | None = None,
        mask: npt.NDArray[np.bool_] | None = None,
    ) -> None: ...
    def step(
        self,
        actions: npt.NDArray[np.float32],
        obs: npt.NDArray[np.float32],
        rewards: npt.NDArray[np.float64],
        terminated: npt.NDArray[np.bool_],
        truncated: npt.NDArray[np.bool_],
        final_obs: npt.NDArray[np.float32],
        final_metrics: npt.NDArray[np.float64],
        reset: npt.NDArray[np.bool_],
    ) -> None: ...
    def episode_seeds(self) -> npt.NDArray[np.uint64]: ...
    def history(self) -> tuple[list[History], list[bool]]:
        """Each sub-environment's history and the NextStep reset flags."""
    def replay(self, state: tuple[list[History], list[bool]]) -> None:
        """Rebuild the state of a ``history()`` by replaying it (bit for bit)."""
    @property
    def num_envs(self) -> int: ...
    @property
    def obs_dim(self) -> int: ...
    @property
    def action_dim(self) -> int: ...

def sensitivities(
    problem: Problem,
    params: list[str],
    seeds: npt.NDArray[np.uint64],
    gains: Sequence[float] | None = None,
    trajectories: bool = False,
) -> dict[str, Any]: ...
def identify(
    problem: Problem,
    logs: list[npt.NDArray[np.float64]],
    params: list[str] | None = None,
    validate: list[npt.NDArray[np.float64]] | None = None,
) -> dict[str, Any]: ...
def design_rank(
    problem: Problem,
    params: list[str] | None = None,
    seeds: npt.NDArray[np.uint64] | None = None,
    problems: list[Problem] | None = None,
    criterion: str = "D",
    realizations: int = 4,
    prior: list[list[float]] | None = None,
    cost_gradient: list[float] | None = None,
) -> dict[str, Any]: ...
def sensitivity_parameters() -> list[str]: ...
def identify_parameters() -> tuple[list[str], list[str]]: ...

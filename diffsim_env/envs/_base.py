"""What the two environments share: the Rust env core, spaces, seeding, rendering."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import diffsim_env._core as _core
from diffsim_env import _args as args
from diffsim_env.problem import ProblemLike, load_problem, with_randomize

#: The environment's settings, ``(name, kind of value)`` in order: the core's one list
#: (``EnvSettings`` in ``src/env.rs``, where their defaults and ranges live). Every
#: environment class takes them as keyword arguments and checks them with :func:`settings`.
SETTINGS: tuple[tuple[str, str], ...] = tuple(_core.EnvCore.settings_fields())
#: The settings an environment of each kind does not take (the gains' bounds are the gain
#: action's, the residual's scale the wheel action's): single and vector envs alike.
NOT_TAKEN = {
    "wheels": ("gain_low", "gain_high"),
    "residual": ("gain_low", "gain_high"),
    "gains": ("residual_scale",),
}

_CHECKS = {
    "count": args.integer,
    "real": args.real,
    "counts": lambda name, v: args.sequence(name, v, args.integer),
    "reals7": lambda name, v: args.sequence(name, v, args.real, 7),
    "bool": args.boolean,
}


def settings(owner: str, given: dict[str, Any], exclude: Sequence[str] = ()) -> dict[str, Any]:
    """The keyword arguments of the Rust env core from an environment's ``**settings``:
    ``None`` keeps the core's default (1 or 10 ticks per step, reward_scale 1, action_penalty
    0, collision_penalty 10, lookahead (10, 25, 50), gains within ``[g/16, 16 g]``,
    residual_scale 0.25). A name that is not a setting of ``owner`` (or is in ``exclude``)
    is a ``TypeError``, as for any unexpected keyword argument; types are checked here (a
    ``TypeError`` naming the argument), values by the core (a ``ValueError``)."""
    kinds = dict(SETTINGS)
    out: dict[str, Any] = {}
    for name, v in given.items():
        if name not in kinds or name in exclude:
            raise TypeError(f"{owner}() got an unexpected keyword argument {name!r}")
        if v is not None:
            out[name] = _CHECKS[kinds[name]](name, v)
    return out


def observation_space(core: Any) -> spaces.Box:
    """The observation space of a Rust env core (its bounds are defined there)."""
    low, high = core.obs_bounds
    return spaces.Box(np.array(low, np.float32), np.array(high, np.float32), dtype=np.float32)


class DiffDriveBaseEnv(gym.Env):
    """Shared machinery; use :class:`DiffDriveWheelsEnv` or :class:`DiffDriveGainsEnv`."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"], "render_fps": 50}

    def __init__(
        self,
        kind: str,
        problem: ProblemLike = "empty",
        randomize: bool | dict[str, Any] | None = None,
        render_mode: str | None = None,
        **settings: Any,
    ):
        """``settings``: the core's keyword arguments, already checked (:func:`settings`)."""
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode: expected one of {self.metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        self.problem = with_randomize(load_problem(problem), randomize)
        self._core_args = (kind, settings)
        self._core = _core.EnvCore(self.problem, kind, **self._core_args[1])
        n_act = self._core.action_dim
        self.action_space = spaces.Box(-1.0, 1.0, shape=(n_act,), dtype=np.float32)
        self.observation_space = observation_space(self._core)
        self.decision_ticks = self._core.decision_ticks
        self.render_mode = render_mode
        self.metadata = dict(self.metadata)
        self.metadata["render_fps"] = max(1, round(1.0 / (self.problem.dt * self.decision_ticks)))
        self._renderer = None
        self._trace: list[tuple[float, float]] = []
        self._closed = False

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode. ``reset(seed=s)`` runs the episode of seed ``s`` (the same as
        ``Simulator(problem, seed=s)``); ``reset()`` continues that seed's sequence."""
        self._check_open()
        args.options_dict(options, ())
        super().reset(seed=seed)
        obs = self._core.reset(seed)
        if self.render_mode is not None:
            if self._renderer is not None and self.problem.randomized:
                self._renderer.close()  # a new task: a new scene
                self._renderer = None
            self._trace = [self._core.pose[:2]]
            if self.render_mode == "human":
                self.render()
        return obs, {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._closed:  # inline: a method call would cost about 10% of a step
            self._check_open()
        obs, reward, terminated, truncated = self._core.step(action)
        # Only the last step of an episode has an info (its metrics); reset's is empty, so
        # that vectorizing wrappers (torchrl's, Gymnasium's) never miss a key they saw before.
        info: dict[str, Any] = {}
        if terminated or truncated:
            info = self._core.metrics()
        if self.render_mode is not None:
            self._trace.append(self._core.pose[:2])
            if self.render_mode == "human":
                self.render()
        return obs, reward, terminated, truncated, info

    def __getstate__(self) -> dict[str, Any]:
        """Picklable and ``copy.deepcopy``-able mid-episode, wrapped or not: the copy continues
        the same episode bit for bit. The Rust core is saved as its episode's seed and actions
        so far and rebuilt by replaying them (deterministic); a render window is not copied
        (the copy opens its own)."""
        state = self.__dict__.copy()
        state["_core"] = self._core.history()
        state["_renderer"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        history = state.pop("_core")
        self.__dict__.update(state)
        kind, settings = self._core_args
        self._core = _core.EnvCore(self.problem, kind, **settings)
        self._core.replay(history)

    @property
    def gains(self) -> list[float]:
        """The controller gains in use."""
        return list(self._core.gains)

    @property
    def episode_seed(self) -> int:
        """The seed of the current episode (``Simulator(problem, seed=env.episode_seed)`` runs
        it again)."""
        return self._core.episode_seed

    @property
    def episode_problem(self) -> _core.Problem:
        """The problem of the current episode (the task drawn for its seed if randomized)."""
        return self._core.problem

    @property
    def pose(self) -> tuple[float, float, float]:
        """The true pose (for rendering and analysis; not part of the observation)."""
        return self._core.pose

    def render(self) -> np.ndarray | None:
        """``rgb_array``: an RGB frame (top view); ``human``: draw it in a window."""
        self._check_open()  # a closed env has let its renderer (and window) go
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode= to make()")
            return None
        if self._renderer is None:
            from diffsim_env.viz.frames import TopViewRenderer

            self._renderer = TopViewRenderer(
                self.episode_problem, human=self.render_mode == "human"
            )
        m = self._core.metrics()
        k = self._core.k
        status = (
            f"t = {k * self.problem.dt:5.2f} s   tick {k}\n"
            f"cost: mean {m['tracking_cost'] if k else 0.0:.3g}, sum {m['tracking_cost'] * k:.3g}"
        )
        frame = self._renderer.draw(self._core.pose, self._core.estimate, self._trace, status)
        return frame if self.render_mode == "rgb_array" else None

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"{type(self).__name__}: used after close(); make a new one")

    def close(self) -> None:
        """Release the renderer; the environment cannot be used afterwards (closing twice is
        fine)."""
        self._closed = True
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

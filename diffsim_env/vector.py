"""Native vectorized environments over the Rust batch engine.

- :class:`DiffDriveVectorEnv`: a ``gymnasium.vector.VectorEnv``; reach it with
  ``gymnasium.make_vec("diffsim_env:DiffDriveGains-v0", num_envs=N)``.
- :class:`diffsim_env.sb3.DiffDriveVecEnv`: a stable-baselines3 ``VecEnv`` over the same
  batch, so that ``PPO("MlpPolicy", DiffDriveVecEnv("DiffDriveWheels-v0", num_envs=16))``
  trains on it.

Both step every sub-environment inside Rust with the GIL released (on all cores once the
work of a call, N x ticks per step x the measured cost of a tick, pays for the hand-off),
writing into arrays the batch allocated once. Sub-environment ``i`` reset with
seed ``s`` runs the same episode, bit for bit, as the single environment reset with seed
``s + i``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

import diffsim_env._core as _core
from diffsim_env import _args as args
from diffsim_env._core import metric_names
from diffsim_env.envs._base import NOT_TAKEN, observation_space, settings
from diffsim_env.problem import ProblemLike, load_problem, with_randomize

#: Per-episode metrics reported at the end of an episode, in the batch's column order.
METRICS = (*metric_names(), "ticks", "mpc_fallbacks")
#: Metrics that count (integers).
COUNTS = ("ticks", "mpc_fallbacks")

_KINDS = {"DiffDriveWheels-v0": "wheels", "DiffDriveGains-v0": "gains"}


def _kind(env_id: str, residual: bool) -> str:
    if not isinstance(env_id, str):
        raise TypeError(f"env_id: expected a string, got {type(env_id).__name__}")
    residual = args.boolean("residual", residual)
    name = env_id.split(":")[-1]
    if name not in _KINDS:
        raise ValueError(f"env_id: expected one of {sorted(_KINDS)}, got {env_id!r}")
    kind = _KINDS[name]
    if residual:
        if kind != "wheels":
            raise ValueError("residual: only DiffDriveWheels-v0 has residual actions")
        kind = "residual"
    return kind


def _seeds(seed: int | Sequence[int] | np.ndarray | None, n: int) -> np.ndarray | None:
    """Per-sub-environment seeds: ``s + i`` for an int, the sequence itself for a sequence."""
    if seed is None:
        return None
    if isinstance(seed, bool):
        raise ValueError("seed: must be an integer or a sequence of integers, got a bool")
    if isinstance(seed, int | np.integer):
        s = int(seed)
        if s < 0 or s + n > 2**64:
            raise ValueError(f"seed: must be in [0, 2**64 - num_envs], got {s}")
        return np.arange(n, dtype=np.uint64) + np.uint64(s)
    arr = np.asarray(seed)
    if arr.shape != (n,):
        raise ValueError(f"seed: expected an int or {n} seeds, got shape {arr.shape}")
    if arr.dtype.kind not in "iu" or (arr.dtype.kind == "i" and (arr < 0).any()):
        raise ValueError("seed: seeds must be non-negative integers")
    return arr.astype(np.uint64)


#: The names of the output buffers of ``BatchCore.buffers``, in order.
_BUFFERS = (
    "obs",
    "rewards",
    "terminated",
    "truncated",
    "final_obs",
    "final_metrics",
    "reset_flags",
)


class _Batch:
    """The Rust batch and its buffers, shared by both adapters."""

    def __init__(
        self,
        owner: str,
        kind: str,
        num_envs: int,
        problem: ProblemLike,
        autoreset: str,
        randomize: bool | dict[str, Any] | None,
        given: dict[str, Any],
    ):
        if not args.is_int(num_envs):
            raise TypeError(f"num_envs: expected an integer, got {num_envs!r}")
        if not 1 <= int(num_envs) <= _core.MAX_ENVS:
            raise ValueError(f"num_envs: must be in [1, {_core.MAX_ENVS}], got {int(num_envs)}")
        core_kwargs = settings(owner, given, exclude=NOT_TAKEN[kind])
        self.problem = with_randomize(load_problem(problem), randomize)
        self._args = (kind, int(num_envs), autoreset, core_kwargs)
        self._open_core()
        n, d = self.core.num_envs, self.core.obs_dim
        self.n, self.obs_dim, self.act_dim = n, d, self.core.action_dim
        self.shape = (n, self.act_dim)
        self.kind = kind
        self.seeded = False
        self.seeds = np.zeros(n, dtype=np.uint64)
        #: Episodes that ended in the last step.
        self.ended = 0

    @classmethod
    def of(
        cls,
        owner: str,
        env_id: str,
        num_envs: int,
        autoreset: str,
        problem: ProblemLike = "empty",
        residual: bool = False,
        randomize: bool | dict[str, Any] | None = None,
        **given: Any,
    ) -> _Batch:
        """The batch of an adapter's arguments (``owner``: its name, for errors)."""
        return cls(owner, _kind(env_id, residual), num_envs, problem, autoreset, randomize, given)

    def _open_core(self) -> None:
        """Make the Rust batch; its output arrays (allocated once, written by every call)
        become this object's ``obs``, ``rewards``, ... ."""
        kind, n, autoreset, core_kwargs = self._args
        self.core = _core.BatchCore(self.problem, kind, n, autoreset, **core_kwargs)
        for name, buf in zip(_BUFFERS, self.core.buffers, strict=True):
            setattr(self, name, buf)

    def __getstate__(self) -> dict[str, Any]:
        # The Rust batch goes as each sub-environment's episode seed and actions so far,
        # replayed on unpickling (deterministic: the same state bit for bit); the buffers
        # are numpy arrays, copied into the new batch's own.
        state = self.__dict__.copy()
        state["core"] = self.core.history()
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        history = state.pop("core")
        saved = {name: state.pop(name) for name in _BUFFERS}
        self.__dict__.update(state)
        self._open_core()
        for name, values in saved.items():
            getattr(self, name)[...] = values
        self.core.replay(history)

    def reset(self, seed: Any = None, mask: np.ndarray | None = None) -> None:
        if isinstance(seed, list | tuple) and any(s is None for s in seed):
            # As Gymnasium's vector envs: a None entry resets that sub-environment without a
            # seed (its own sequence; a random one before any seed), the others with theirs.
            if len(seed) != self.n:
                raise ValueError(f"seed: expected an int or {self.n} seeds, got {len(seed)}")
            given = np.array([s is not None for s in seed])
            todo = np.ones(self.n, bool) if mask is None else np.asarray(mask, dtype=bool)
            if (todo & ~given).any():
                self.reset(None, todo & ~given)
            if (todo & given).any():
                self.reset([0 if s is None else s for s in seed], todo & given)
            return
        seeds = _seeds(seed, self.n)
        if seeds is None and not self.seeded:
            seeds = _seeds(
                int(np.random.SeedSequence().generate_state(1, np.uint64)[0] >> 1), self.n
            )
        if mask is not None:
            mask = np.asarray(mask)
            if mask.shape != (self.n,) or mask.dtype != np.bool_:
                raise ValueError(f"reset_mask: expected a bool array of shape ({self.n},)")
        self.core.reset(seeds, mask)
        self.ended = 0
        self.seeded = True
        self.seeds = self.core.episode_seeds()

    def step(self, actions: Any) -> int:
        """Step with ``actions``; returns how many episodes ended in the step."""
        a = actions
        # The common case, a C-contiguous float32 array of the right shape, goes as it is.
        if not (
            type(a) is np.ndarray
            and a.dtype == np.float32
            and a.shape == self.shape
            and a.flags.c_contiguous
        ):
            a = self._actions(a)
        self.ended, resets = self.core.step(a)
        if resets:
            self.seeds = self.core.episode_seeds()
        return self.ended

    def _actions(self, actions: Any) -> np.ndarray:
        """``actions`` as a C-contiguous float32 array of shape (N, action_dim), or an error
        naming them."""
        try:
            a = np.asarray(actions)
        except Exception as e:  # ragged nested lists
            raise ValueError(f"actions: not an array of numbers ({e})") from None
        if a.dtype != np.float32:
            if a.dtype.kind not in "fiu":
                raise ValueError(f"actions: expected a float array, got dtype {a.dtype}")
            wide = a.astype(np.float64)
            if not (np.abs(wide) <= np.finfo(np.float32).max).all():
                bad = wide[~(np.abs(wide) <= np.finfo(np.float32).max)].flat[0]
                raise ValueError(f"actions: must be finite float32 values, got {bad}")
            a = wide.astype(np.float32)
        if a.shape != self.shape:
            raise ValueError(f"actions: expected shape ({self.n}, {self.act_dim}), got {a.shape}")
        return np.ascontiguousarray(a)

    def ended_mask(self) -> np.ndarray:
        """Mask of the sub-environments whose episode ended in the last step."""
        return ~np.isnan(self.final_metrics[:, 0])

    def metrics_info(self, mask: np.ndarray) -> dict[str, Any]:
        """Episode metrics of the masked sub-environments, Gymnasium-style (arrays + masks)."""
        info: dict[str, Any] = {}
        for j, name in enumerate(METRICS):
            col = self.final_metrics[:, j]
            if name == "collided":
                col = np.nan_to_num(col) > 0.5
            elif name in COUNTS:
                col = np.nan_to_num(col).astype(np.int64)
            else:
                col = np.where(mask, col, 0.0)
            info[name] = col
            info[f"_{name}"] = mask.copy()
        return info


class DiffDriveVectorEnv(VectorEnv):
    """``num_envs`` copies of ``DiffDriveWheels-v0`` or ``DiffDriveGains-v0`` stepped in Rust.

    Spaces, reward, termination and truncation are those of the single environment (see its
    docstring); ``single_observation_space`` and ``single_action_space`` are its spaces.

    Args:
        env_id: ``"DiffDriveWheels-v0"`` or ``"DiffDriveGains-v0"`` (a ``diffsim_env:``
            prefix is accepted).
        num_envs: number of sub-environments (>= 1).
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` (default) or ``SAME_STEP`` (then
            ``infos["final_obs"]`` and ``infos["final_info"]`` hold the ended episodes) or
            ``DISABLED`` (reset ended sub-environments yourself with
            ``reset(options={"reset_mask": mask})``).
        copy: return a copy of the observations (default); ``False`` returns the internal
            buffer, overwritten by the next step. Rewards, ``terminated`` and ``truncated``
            are new arrays every step either way, as in Gymnasium's vector envs.

    The other arguments (``problem``, ``residual``, ``decision_ticks``, ``reward_scale``,
    ``action_penalty``, ``collision_penalty``, ``lookahead``, ``gain_low``, ``gain_high``,
    ``residual_scale``, ``randomize``) are those of the single environment.

    ``reset(seed=s)`` seeds sub-environment ``i`` with ``s + i`` (or ``seed[i]`` for a list,
    where ``None`` leaves that one to its own sequence, as in Gymnasium's vector envs);
    later episodes continue each sub-environment's seed sequence exactly as the single
    environment's ``reset()`` does. The episode metrics arrive in ``infos`` at the end of each
    episode (``tracking_cost``, ``rms_pos``, ``rms_heading``, ``final_error``, ``collided``,
    ``tracking_cost_legacy``, ``ticks``, ``mpc_fallbacks``, each with its ``_name`` mask).
    """

    metadata: ClassVar[dict[str, Any]] = {
        "autoreset_mode": AutoresetMode.NEXT_STEP,
        "render_modes": [],
    }

    def __init__(
        self,
        env_id: str = "DiffDriveWheels-v0",
        num_envs: int = 1,
        problem: ProblemLike = "empty",
        residual: bool = False,
        *,
        randomize: bool | dict[str, Any] | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        copy: bool = True,
        render_mode: str | None = None,
        **settings: Any,
    ):
        if render_mode is not None:
            raise ValueError(
                "render_mode: the vector environment does not render; use a single env"
            )
        try:
            mode = AutoresetMode(autoreset_mode)
        except (ValueError, TypeError):
            modes = ", ".join(m.value for m in AutoresetMode)
            raise ValueError(
                f"autoreset_mode: expected an AutoresetMode or one of {modes}, "
                f"got {autoreset_mode!r}"
            ) from None
        self.copy = args.boolean("copy", copy)
        self._b = _Batch.of(
            type(self).__name__,
            env_id,
            num_envs,
            mode.value,
            problem=problem,
            residual=residual,
            randomize=randomize,
            **settings,
        )
        self.num_envs = self._b.n
        self.autoreset_mode = mode
        self.metadata = {**self.metadata, "autoreset_mode": mode}
        self.single_observation_space = observation_space(self._b.core)
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(self._b.act_dim,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.problem = self._b.problem
        self.render_mode = None

    def reset(
        self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every sub-environment (or those of ``options["reset_mask"]``)."""
        b = self._open()
        mask = args.options_dict(options, ("reset_mask",)).get("reset_mask")
        b.reset(seed, mask)  # validates the seeds
        # VectorEnv.reset seeds the vector env's own np_random, which takes one int.
        super().reset(seed=seed if isinstance(seed, int) and not isinstance(seed, bool) else None)
        return self._out(self._b.obs), {}

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        b = self._b
        if b is None:
            self._open()
        # Reset's info is empty and a step's holds only the metrics of the episodes that
        # ended in it (with their masks), so vectorizing wrappers such as torchrl's never
        # miss a key they saw before; the seeds are in `episode_seeds`. The core counts the
        # ended episodes: a step where none ended looks at no array.
        infos: dict[str, Any] = {}
        if b.step(actions):
            ended = b.ended_mask()
            metrics = b.metrics_info(ended)
            if self.autoreset_mode == AutoresetMode.SAME_STEP:
                final_obs = np.full(self.num_envs, None, dtype=object)
                idx = np.flatnonzero(ended)
                final_obs[idx] = list(b.final_obs[idx].copy())
                infos.update(
                    final_obs=final_obs,
                    _final_obs=ended,
                    final_info=metrics,
                    _final_info=ended.copy(),
                )
            else:
                infos.update(metrics)
        # As Gymnasium's own vector envs: ``copy`` is about the observations; rewards and
        # flags are fresh arrays every step (a buffer that keeps them must see each step's).
        obs = b.obs.copy() if self.copy else b.obs
        return obs, b.rewards.copy(), b.terminated.copy(), b.truncated.copy(), infos

    @property
    def episode_seeds(self) -> np.ndarray:
        """The seed of each sub-environment's current episode (uint64): the single env reset
        with it runs the same episode."""
        return self._b.seeds.copy()

    def _out(self, a: np.ndarray) -> np.ndarray:
        return a.copy() if self.copy else a

    def _open(self) -> _Batch:
        if self._b is None:
            raise RuntimeError("DiffDriveVectorEnv: used after close(); make a new one")
        return self._b

    def close_extras(self, **kwargs: Any) -> None:
        self._b = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        if self._b is None:
            return f"DiffDriveVectorEnv(closed, num_envs={self.num_envs})"
        return f"DiffDriveVectorEnv({self._b.kind}, num_envs={self.num_envs})"


def make_vector_wheels(num_envs: int = 1, **kwargs: Any) -> DiffDriveVectorEnv:
    """``vector_entry_point`` of ``DiffDriveWheels-v0``."""
    return DiffDriveVectorEnv("DiffDriveWheels-v0", num_envs=num_envs, **kwargs)


def make_vector_gains(num_envs: int = 1, **kwargs: Any) -> DiffDriveVectorEnv:
    """``vector_entry_point`` of ``DiffDriveGains-v0``."""
    return DiffDriveVectorEnv("DiffDriveGains-v0", num_envs=num_envs, **kwargs)


def batch_rollout(
    problem: ProblemLike,
    knobs: Any = None,
    seeds: Any = None,
    threads: int | None = None,
    *,
    gains: Any = None,
    filter: bool = False,
) -> dict[str, np.ndarray]:
    """Whole episodes for every row of the law's knobs and every seed, in one batch
    whatever the law.

    Args:
        problem: a bundled name, a YAML path, a dict or a ``Problem``.
        knobs: knob rows, an array of shape ``(M, K)`` (or ``(K,)`` for one row): per row the
            values of the problem's law's knobs (``problem.knobs``, in its order): the
            geometric law's 7 gains ``[kx, ky, ktheta, kp_r, kp_l, ki_r, ki_l]``, finite and
            >= 0, or MPC's 4 weights ``[position, heading, effort, rate]``. ``None``: the
            problem as it is (one row).
        seeds: ``R`` non-negative integer seeds (the same for every row: common random
            numbers).
        threads: worker threads (default: all cores).
        gains: instead of ``knobs``, rows of shape ``(M, 7)`` of the geometric law's gains
            whatever the law (with MPC, those of its fallback law). The keyword of this
            argument before knob rows; for the geometric law ``gains=`` and ``knobs=`` are
            the same rows.
        filter: the knob rows hold, after the law's, the filter's process noise
            ``[proc_pos_std, proc_theta_std]`` (``problem.tuning_knobs(filter=True)``).

    Returns:
        a dict of ``(M, R)`` arrays: ``tracking_cost``, ``rms_pos``, ``rms_heading``,
        ``final_error``, ``tracking_cost_legacy`` (float64), ``collided`` (bool), ``ticks``
        and ``mpc_fallbacks`` (int64). Entry ``[m, r]`` equals
        ``Simulator(problem.with_knobs(knobs[m]), seed=seeds[r]).run()`` (with ``gains``:
        ``problem.with_gains(gains[m])``), bit for bit.
    """
    p = load_problem(problem)
    if seeds is None:
        raise TypeError("batch_rollout() missing required argument: 'seeds'")
    if knobs is not None and gains is not None:
        raise TypeError("batch_rollout: give knobs or gains (gain rows), not both")
    rows = {}
    for name, v in (("knobs", knobs), ("gains", gains)):
        if v is not None:
            a = args.real_array(name, v)
            if a.ndim == 1:
                a = a[None, :]
            width = 7 if name == "gains" else len(p.tuning_knobs(bool(filter))["names"])
            if a.ndim != 2 or (name == "gains" and a.shape[1] != width):
                raise ValueError(f"{name}: expected shape (M, {width}), got {a.shape}")
            rows[name] = np.ascontiguousarray(a)
    try:
        s = np.asarray(seeds)
    except Exception as e:
        raise ValueError(f"seeds: not an array of integers ({e})") from None
    if s.ndim != 1 or s.dtype.kind not in "iu" or (s.dtype.kind == "i" and (s < 0).any()):
        raise ValueError("seeds: expected a 1-D array of non-negative integers")
    if threads is not None:
        threads = args.integer("threads", threads, minimum=1)
    out = _core.batch_rollout(
        p,
        rows.get("knobs"),
        np.ascontiguousarray(s.astype(np.uint64)),
        threads,
        gains=rows.get("gains"),
        filter=bool(filter),
    )
    result = {name: out[:, :, j] for j, name in enumerate(METRICS)}
    result["collided"] = result["collided"] > 0.5
    for name in COUNTS:
        result[name] = result[name].astype(np.int64)
    return result

"""A stable-baselines3 ``VecEnv`` over the Rust batch engine (needs the ``train`` extra)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import torch.nn as nn
from gymnasium import spaces
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnv
from stable_baselines3.sac.policies import SACPolicy

from diffsim_env import _args as args
from diffsim_env.envs._base import observation_space
from diffsim_env.vector import COUNTS, METRICS, _Batch


class DiffDriveVecEnv(VecEnv):
    """A stable-baselines3 ``VecEnv`` over the Rust batch.

    ``infos[i]`` holds ``terminal_observation`` and ``TimeLimit.truncated`` at the end of
    an episode (SB3's conventions), plus the episode metrics and an ``episode`` entry
    (``r``: return, ``l``: length in steps) so SB3 logs ``rollout/ep_rew_mean`` without a
    ``VecMonitor``. Arguments as for :class:`DiffDriveVectorEnv`; ``seed`` fixes the seeds
    of the next reset (sub-environment ``i`` gets ``seed + i``).
    """

    def __init__(
        self,
        env_id: str = "DiffDriveWheels-v0",
        num_envs: int = 1,
        *,
        seed: int | None = None,
        **kwargs: Any,
    ):
        """``kwargs``: ``problem``, ``residual``, ``randomize`` and the settings, as for
        :class:`DiffDriveVectorEnv`."""
        self._b = _Batch.of(type(self).__name__, env_id, num_envs, "SameStep", **kwargs)
        super().__init__(
            self._b.n,
            observation_space(self._b.core),
            spaces.Box(-1.0, 1.0, shape=(self._b.act_dim,), dtype=np.float32),
        )
        self.problem = self._b.problem
        self.env_id = env_id
        self._next_seed = seed
        self._actions: np.ndarray | None = None
        self._ep_return = np.zeros(self.num_envs, dtype=np.float64)
        self._ep_len = np.zeros(self.num_envs, dtype=np.int64)

    def reset(self) -> np.ndarray:
        b = self._open()
        # Options of set_options(), as DummyVecEnv passes them on: the environments take none,
        # so any key is an error naming it (as the single environment's reset gives).
        given = self._options
        self._reset_options()  # options are for one reset, taken or refused
        for options in given:
            args.options_dict(options, ())
        seed, self._next_seed = self._next_seed, None
        b.reset(seed)
        self._ep_return[:] = 0.0
        self._ep_len[:] = 0
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return b.obs.copy()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        b = self._open()
        b.step(self._actions)
        self._ep_return += b.rewards
        self._ep_len += 1
        dones = b.terminated | b.truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if b.ended:
            self._end_infos(infos, dones)
            self._ep_return[dones] = 0.0
            self._ep_len[dones] = 0
        return b.obs.copy(), b.rewards.astype(np.float32), dones, infos

    def _end_infos(self, infos: list[dict[str, Any]], dones: np.ndarray) -> None:
        """The infos of the sub-environments whose episode ended (SB3's conventions)."""
        b = self._b
        for i in np.flatnonzero(dones):
            m = b.final_metrics[i]
            infos[i] = {
                "terminal_observation": b.final_obs[i].copy(),
                "TimeLimit.truncated": bool(b.truncated[i] and not b.terminated[i]),
                "episode": {"r": float(self._ep_return[i]), "l": int(self._ep_len[i])},
                **{
                    name: (
                        bool(m[j] > 0.5)
                        if name == "collided"
                        else int(m[j])
                        if name in COUNTS
                        else float(m[j])
                    )
                    for j, name in enumerate(METRICS)
                },
            }

    def seed(self, seed: int | None = None) -> list[int]:
        """The seeds of the next reset, ``seed + i``; ``None`` draws ``seed`` (as SB3's
        ``VecEnv.seed``)."""
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._next_seed = seed
        return [seed + i for i in range(self.num_envs)]

    def close(self) -> None:
        self._b = None  # type: ignore[assignment]

    def _open(self) -> Any:
        if self._b is None:
            raise RuntimeError("DiffDriveVecEnv: used after close(); make a new one")
        return self._b

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        n = len(self._get_indices(indices))
        if attr_name == "render_mode":
            return [None] * n
        if hasattr(self, attr_name):
            return [getattr(self, attr_name)] * n
        raise AttributeError(f"DiffDriveVecEnv has no attribute {attr_name!r}")

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        raise AttributeError("DiffDriveVecEnv sub-environments have no settable attributes")

    def env_method(
        self, method_name: str, *args: Any, indices: Any = None, **kwargs: Any
    ) -> list[Any]:
        raise AttributeError(f"DiffDriveVecEnv sub-environments have no method {method_name!r}")

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: Any = None) -> list[bool]:
        # The episode infos are a Monitor's (``episode``: ``r``, ``l``), so answer as a Monitor
        # would: SB3's evaluate_policy asks this before it reads them (and warns otherwise).
        return [wrapper_class is Monitor] * len(self._get_indices(indices))

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.num_envs


class LayerNormSACPolicy(SACPolicy):
    """SB3's SAC ``MlpPolicy`` whose critics (and their targets) normalize every hidden
    layer (``LayerNorm`` after each hidden ``Linear``, before its activation); the actor is
    unchanged (as in RLPD and BRO). Here they lowered SAC's validation cost in the same
    19.5 minutes from 0.0031 to 0.0018 on wheel commands, and helped the residual policy
    (README, Results).

    Defined here, in the package, so that a saved model loads wherever ``diffsim_env``
    is installed (SB3 stores the policy class by reference).
    """

    def make_critic(self, features_extractor: Any = None) -> Any:
        critic = super().make_critic(features_extractor)
        for i, q in enumerate(critic.q_networks):
            layers = list(q)
            normed: list[nn.Module] = []
            for j, layer in enumerate(layers):
                normed.append(layer)
                if isinstance(layer, nn.Linear) and j < len(layers) - 1:
                    normed.append(nn.LayerNorm(layer.out_features))
            net = nn.Sequential(*normed)
            critic.q_networks[i] = net
            critic.add_module(f"qf{i}", net)  # replaces the registered module of that name
        return critic

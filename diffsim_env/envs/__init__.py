"""Gymnasium environments over the Rust core."""

from __future__ import annotations

from typing import Any

from diffsim_env.envs.gains import DiffDriveGainsEnv
from diffsim_env.envs.wheels import DiffDriveWheelsEnv

__all__ = ["ENV_CLASSES", "DiffDriveGainsEnv", "DiffDriveWheelsEnv", "make_env"]

#: The environment ids and their classes: the one map (the vector env's kinds, evaluation and
#: a policy on board read it).
ENV_CLASSES: dict[str, type] = {
    "DiffDriveWheels-v0": DiffDriveWheelsEnv,
    "DiffDriveGains-v0": DiffDriveGainsEnv,
}


def make_env(env_id: str, **kwargs: Any) -> Any:
    """The single environment of ``env_id`` (with or without the ``diffsim_env:`` prefix),
    built with ``kwargs``; a ``ValueError`` naming ``env_id`` for another id."""
    cls = ENV_CLASSES.get(str(env_id).split(":")[-1])
    if cls is None:
        raise ValueError(f"env_id: expected one of {sorted(ENV_CLASSES)}, got {env_id!r}")
    return cls(**kwargs)

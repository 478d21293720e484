"""Gymnasium environments over the Rust core."""

from diffsim_env.envs.gains import DiffDriveGainsEnv
from diffsim_env.envs.wheels import DiffDriveWheelsEnv

__all__ = ["DiffDriveGainsEnv", "DiffDriveWheelsEnv"]

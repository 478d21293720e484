"""The optional dependencies and the extra of diffsim-env that installs each: a command whose
optional module is missing says which extra to install, in one line (the CLI's and
``python -m diffsim_env.train``'s one rule)."""

from __future__ import annotations

#: Optional modules, by import name, and the extra of diffsim-env that installs each.
OPTIONAL_MODULES = {
    **dict.fromkeys(
        ("scipy", "optuna", "cmaes", "stable_baselines3", "torch", "yaml", "tensorboard", "rich"),
        "train",
    ),
    "rl_zoo3": "zoo",
    "torchrl": "torchrl",
    "tensordict": "torchrl",
    "ray": "rllib",
    "rosbags": "bags",
}


def missing_extra(e: BaseException) -> str | None:
    """For a missing optional module, the one line that names the extra to install."""
    if not isinstance(e, ModuleNotFoundError):
        return None
    name = (e.name or "").partition(".")[0]
    extra = OPTIONAL_MODULES.get(name)
    if extra is None:
        return None
    return f'{name} is not installed (an optional dependency): pip install "diffsim-env[{extra}]"'

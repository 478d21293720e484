"""diffsim_env: a differential-drive robot simulator with a Rust core, as Gymnasium environments.

Quick start::

    import gymnasium as gym
    import diffsim_env

    problem = diffsim_env.load_problem("empty")        # a bundled name, a path or a dict
    sim = diffsim_env.Simulator(problem, seed=0)
    metrics = sim.run()                                 # whole episode with the controller
    log = sim.log()                                     # dict of 1-D numpy arrays

    env = gym.make("diffsim_env:DiffDriveGains-v0")     # or DiffDriveWheels-v0
    obs, info = env.reset(seed=0)
"""

try:
    from diffsim_env._core import Problem, metric_names, signals
except ModuleNotFoundError as e:  # a source checkout's folder, imported instead of the install
    if e.name != "diffsim_env._core":
        raise
    raise ModuleNotFoundError(
        f"No module named 'diffsim_env._core': {__path__[0]} is a source folder without the "
        "compiled extension (Python found it before the installed package, as it does inside "
        "a clone); run from another directory, or install editable (pip install -e .)",
        name=e.name,
    ) from None
from diffsim_env.identify import identify
from diffsim_env.problem import (
    bundled_models,
    bundled_problems,
    load_problem,
    model_path,
    problem_path,
    with_randomize,
)
from diffsim_env.sensitivity import sensitivities
from diffsim_env.simulator import Simulator

__all__ = [
    "DiffDriveVectorEnv",
    "Onboard",
    "Problem",
    "Simulator",
    "active_tune",
    "batch_rollout",
    "bundled_models",
    "bundled_problems",
    "identify",
    "load_problem",
    "metric_names",
    "model_path",
    "problem_path",
    "sensitivities",
    "signals",
    "with_randomize",
]
__version__ = "0.1.0"


#: Names imported on first use: the SB3 adapter imports torch; the active loop, the vector
#: env and the onboard stack the tuner and Gymnasium's spaces (a command that needs none of
#: them, such as ``diffsim identify``, starts without them).
_LAZY = {
    "DiffDriveVecEnv": "diffsim_env.sb3",
    "active_tune": "diffsim_env.active",
    "DiffDriveVectorEnv": "diffsim_env.vector",
    "batch_rollout": "diffsim_env.vector",
    "Onboard": "diffsim_env.onboard",
}


def __getattr__(name: str) -> object:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'diffsim_env' has no attribute {name!r}")


def _register() -> None:
    from gymnasium.envs.registration import register, registry

    for env_id, entry, vector in (
        (
            "DiffDriveWheels-v0",
            "diffsim_env.envs.wheels:DiffDriveWheelsEnv",
            "diffsim_env.vector:make_vector_wheels",
        ),
        (
            "DiffDriveGains-v0",
            "diffsim_env.envs.gains:DiffDriveGainsEnv",
            "diffsim_env.vector:make_vector_gains",
        ),
    ):
        if env_id not in registry:
            register(id=env_id, entry_point=entry, vector_entry_point=vector)


_register()

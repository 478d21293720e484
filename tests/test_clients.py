"""RL libraries nobody here wrote, used as their documentation says: torchrl's GymEnv
(batched and single) and rl-zoo3's training and evaluation scripts. (Ray RLlib runs in its
own virtual environment: tests/rllib.)"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
IDS = ["diffsim_env:DiffDriveWheels-v0", "diffsim_env:DiffDriveGains-v0"]


@pytest.fixture(scope="module")
def torchrl():
    # Required, not skipped: the dev extra installs torchrl and rl-zoo3.
    import torch
    import torchrl

    torch.set_num_threads(1)
    return torchrl


def test_torchrl_batched_gym_env_across_episode_ends(torchrl):
    from torchrl.envs import GymEnv, check_env_specs

    # num_envs=4: torchrl steps a Gymnasium AsyncVectorEnv of 4 worker processes.
    env = GymEnv(IDS[1], num_envs=4, problem="feasible", decision_ticks=10)
    try:
        assert tuple(env.batch_size) == (4,)
        check_env_specs(env)
        env.set_seed(0)
        td = env.rollout(120, break_when_any_done=False)
        assert td.batch_size == (4, 120)
        done = td["next", "done"].squeeze(-1)
        # Every episode of `feasible` is 501 ticks, 51 steps of 10: each sub-environment
        # ends its first two episodes at steps 51 and 102 and goes on into the third.
        assert done.sum(dim=1).tolist() == [2, 2, 2, 2], done.nonzero()
        assert done[:, 50].all() and done[:, 101].all()
        reward = td["next", "reward"].numpy()
        assert np.isfinite(reward).all() and (reward <= 0).all()
        obs = td["next", "observation"].numpy()
        assert obs.shape == (4, 120, 22) and np.isfinite(obs).all()
        # After an episode end the next observation is a fresh episode's (all time left).
        assert np.allclose(td["observation"][:, 51, 14].numpy(), 1.0)
    finally:
        env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_torchrl_single_gym_env(torchrl, env_id):
    from torchrl.envs import GymEnv, check_env_specs

    env = GymEnv(env_id, problem="obstacles", decision_ticks=10)
    check_env_specs(env)
    td = env.rollout(120, break_when_any_done=False)
    assert td["next", "done"].any()  # crossed an episode end (obstacles: 51 steps)
    env.close()


def _zoo(*args: str, cwd: Path) -> str:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        [sys.executable, "-m", *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc.stdout


@pytest.mark.parametrize(
    ("env_id", "config"),
    [("DiffDriveGains-v0", "ppo_gains.yaml"), ("DiffDriveWheels-v0", "ppo_residual.yaml")],
)
def test_rl_zoo3_hyperparameters_are_the_shipped_models(env_id, config):
    """train/rl_zoo3/ppo.yml restates the SB3 run configs in rl-zoo3's format: same values."""
    import ast

    import yaml

    zoo = yaml.safe_load((ROOT / "train" / "rl_zoo3" / "ppo.yml").read_text())[env_id]
    cfg = yaml.safe_load((ROOT / "train" / "configs" / config).read_text())
    assert zoo["env_kwargs"] == cfg["env_kwargs"]
    assert (zoo["n_envs"], zoo["n_timesteps"]) == (cfg["num_envs"], cfg["total_timesteps"])

    def call_kwargs(text):  # "dict(a=1, ...)" or "{'a': 1, ...}" as rl-zoo3 evaluates it
        node = ast.parse(text, mode="eval").body
        if isinstance(node, ast.Call):
            return {k.arg: ast.literal_eval(k.value) for k in node.keywords}
        return ast.literal_eval(node)

    assert call_kwargs(zoo["normalize"]) == cfg["vecnormalize"]
    hp = dict(cfg["hyperparams"])
    assert call_kwargs(zoo["policy_kwargs"]) == hp.pop("policy_kwargs")
    lr = hp.pop("learning_rate")
    assert float(zoo["learning_rate"].removeprefix("lin_")) == float(lr.removeprefix("lin_"))
    assert zoo["learning_rate"].startswith("lin_") == lr.startswith("lin_")
    for key, value in hp.items():
        assert zoo[key] == value, key


@pytest.mark.parametrize("env_id", ["DiffDriveGains-v0", "DiffDriveWheels-v0"])
def test_rl_zoo3_trains_and_evaluates_with_the_shipped_hyperparameters(tmp_path, env_id):
    import rl_zoo3  # noqa: F401  (required: the dev extra installs it)

    conf = ROOT / "train" / "rl_zoo3" / "ppo.yml"
    common = ["--algo", "ppo", "--gym-packages", "diffsim_env", "--env", env_id, "-f", "logs"]
    out = _zoo(
        "rl_zoo3.train",
        *common,
        "--conf-file",
        str(conf),
        "--seed",
        "0",
        "--device",
        "cpu",
        "-n",
        "4096",
        "--eval-freq",
        "-1",
        cwd=tmp_path,
    )
    # It used the file's hyperparameters (16 environments, VecNormalize), not the defaults.
    assert "Using 'default' hyperparameters" not in out
    assert "Using 16 environments" in out and "Normalization activated" in out
    run = tmp_path / "logs" / "ppo" / f"{env_id}_1"
    assert (run / f"{env_id}.zip").is_file()
    assert (run / env_id / "vecnormalize.pkl").is_file()
    assert int(re.search(r"total_timesteps\s*\|\s*(\d+)", out).group(1)) >= 4096
    out = _zoo(
        "rl_zoo3.enjoy",
        *common,
        "--exp-id",
        "1",
        "--no-render",
        "--deterministic",
        "-n",
        "600",
        cwd=tmp_path,
    )
    assert re.search(r"Mean reward: -?\d", out), out[-2000:]

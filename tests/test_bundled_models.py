"""The models shipped in the package: each loads into the environment it was trained on as
the environment is now, and all six keep their margins on fresh tasks.

The README's results table is `scripts/results_table.py` on 10,000 tasks from seed 13e9; here
200 tasks from seed 8e9 (neither training, validation nor the published evaluation used them),
so that a model retrained, or an environment changed under a shipped model, is caught.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import diffsim_env
from diffsim_env.evaluate import evaluate, load_run

pytest.importorskip("stable_baselines3")
SEED = 8_000_000_000


@pytest.mark.parametrize("name", diffsim_env.bundled_models())
def test_train_models_is_the_bundled_models(name):
    # train/models/NAME/model.zip, the path the training docs use, is the shipped model.
    root = Path(__file__).resolve().parents[1]
    assert (root / "train" / "models" / name / "model.zip").resolve() == load_run(name)[0].resolve()


@pytest.mark.parametrize("name", diffsim_env.bundled_models())
def test_model_fits_its_environment(name, tmp_path):
    import gymnasium as gym
    from stable_baselines3.common.save_util import load_from_zip_file

    path, cfg = load_run(name)
    data, _, _ = load_from_zip_file(path, device="cpu")
    env = gym.make(f"diffsim_env:{cfg['env_id']}", **cfg["env_kwargs"])
    assert data["observation_space"].shape == env.observation_space.shape
    assert data["action_space"].shape == env.action_space.shape
    # The run's record: what it was trained on, for how long, and how it was chosen.
    for key in ("command", "wall_seconds", "timesteps", "model_from_step", "validation_cost"):
        assert key in cfg["trained"], key
    assert (path.parent / "curve.csv").is_file() and (path.parent / "curve.png").is_file()
    res = evaluate(name, episodes=8, seed=SEED, out_dir=tmp_path, replay_episode=False)
    assert np.isfinite(res["policy"]["tracking_cost"]["mean"])


@pytest.mark.parametrize(
    "name, problem",
    [
        ("ppo_gains", "random_tracks_tuned"),
        ("ppo_residual", "random_tracks_tuned"),
        ("ppo_residual_mpc", "random_tracks_mpc"),
        ("sac_residual", "random_tracks_tuned"),
        ("ppo_wheels", "random_tracks"),
        ("sac_wheels", "random_tracks"),
    ],
)
def test_model_beats_its_problems_gains_on_fresh_tasks(name, problem, tmp_path):
    # Gain and residual policies act on the tuned controller; wheel policies replace the given one.
    res = evaluate(name, episodes=200, seed=SEED, out_dir=tmp_path, replay_episode=False)
    assert res["problem"] == problem
    diff = res["difference"]["tracking_cost_policy_minus_default"]
    assert diff["ci95"][1] < 0, diff

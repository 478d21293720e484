"""A short real stable-baselines3 PPO run on each environment id."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import diffsim_env  # noqa: F401

sb3 = pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")


@pytest.mark.slow
@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [
        ("diffsim_env:DiffDriveWheels-v0", {"problem": "feasible", "residual": True}),
        ("diffsim_env:DiffDriveGains-v0", {"problem": "feasible"}),
    ],
)
def test_short_ppo_run(env_id, kwargs, tmp_path):
    torch.set_num_threads(1)
    env = gym.make(env_id, **kwargs)
    model = sb3.PPO("MlpPolicy", env, n_steps=512, batch_size=128, n_epochs=2, seed=0, verbose=0)
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=2048)
    after = list(model.policy.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True))
    path = tmp_path / "ppo.zip"
    model.save(path)
    loaded = sb3.PPO.load(path, env=env)
    obs, _ = env.reset(seed=0)
    action, _ = loaded.predict(obs, deterministic=True)
    assert env.action_space.contains(action.astype(np.float32))
    obs, reward, _term, _trunc, _info = env.step(action)
    assert np.isfinite(reward)

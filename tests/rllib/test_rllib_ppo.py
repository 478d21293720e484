"""Ray RLlib (new API stack): PPO with 2 remote env runners, each stepping diffsim's native
vector env, for one iteration on a local Ray instance. Runs in RLlib's own virtual
environment (``scripts/setup_rllib.sh``; RLlib pins an older gymnasium): ``scripts/test.sh``
runs it there with ``DIFFSIM_RLLIB=1``."""

from __future__ import annotations

import json

import pytest
import ray  # required: this directory runs only where RLlib is installed

from train.rllib_ppo import build_config, train


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=3, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def test_ppo_with_two_env_runners_on_the_native_vector_env(local_ray, tmp_path):
    summary = train(
        "DiffDriveGains-v0",
        env_runners=2,
        envs_per_runner=8,
        iterations=1,
        out=tmp_path,
        rollout_steps=64,
        num_epochs=2,
        quiet=True,
        # Fixed 51-step episodes (501 ticks of 10), so that each sub-environment ends one.
        env_config={"problem": "feasible"},
    )
    (it,) = summary["iterations"]
    # 2 runners x 8 sub-environments x 64 steps, and every sub-environment ended an episode.
    assert it["env_steps"] >= 2 * 8 * 64
    assert it["episodes"] >= 16 and it["episode_return_mean"] < 0
    assert it["steps_per_second"] > 0
    assert (tmp_path / "checkpoint" / "rllib_checkpoint.json").is_file()
    assert json.loads((tmp_path / "summary.json").read_text())["env_runners"] == 2


def test_the_env_runners_are_remote_and_step_diffsim_in_rust(local_ray):
    algo = build_config("DiffDriveWheels-v0", 2, 4, rollout_steps=32, num_epochs=1).build_algo()
    try:
        kinds = algo.env_runner_group.foreach_env_runner(
            lambda r: (type(r.env.unwrapped).__name__, r.env.unwrapped.num_envs),
            local_env_runner=False,
        )
        assert kinds == [("DiffDriveVectorEnv", 4)] * 2
        result = algo.train()
        assert result["env_runners"]["num_env_steps_sampled"] >= 2 * 4 * 32
    finally:
        algo.stop()

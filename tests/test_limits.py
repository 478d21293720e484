"""Inputs at the edges: sizes, limits and the ordering of what the agent observes."""

from __future__ import annotations

import itertools
import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import diffsim_env
from diffsim_env import DiffDriveVectorEnv, Simulator, load_problem, with_randomize


def test_oversized_problems_are_value_errors_not_aborts():
    d = load_problem("ideal").to_dict()
    d["sim_time"], d["time_step"] = 1e6, 1e-3  # 1e9 ticks
    with pytest.raises(ValueError, match="time_step: sim_time / time_step must be at most"):
        load_problem(d)
    d = load_problem("ideal").to_dict()
    d["sim_time"] = 30_000.0  # 3e6 ticks: valid, but too long to log
    p = load_problem(d)
    with pytest.raises(ValueError, match="log: 3000001 ticks is more than a log keeps"):
        Simulator(p, seed=0)
    assert Simulator(p, seed=0, log=False).n_ticks == 3_000_001


def test_a_robot_too_slow_for_any_track_is_refused_at_load_time():
    # It used to fall back silently to the problem's own track.
    with pytest.raises(ValueError, match=r"randomize.track: no feasible track for seed 0"):
        with_randomize(load_problem("random_tracks"), {"track": {"speed": 1e-9}})


@pytest.mark.parametrize("n", [2**62, 10**13, -1])
def test_absurd_num_envs(n):
    with pytest.raises(ValueError, match="num_envs"):
        DiffDriveVectorEnv("DiffDriveWheels-v0", num_envs=n)


def test_a_batch_of_randomized_tasks_counts_their_longest_references_and_the_action_record():
    # The memory bound counted the first task's reference alone: 50,000 random_tracks
    # environments passed as 3.3 GB and grew to about 11 GB (longer tasks, the action record).
    with pytest.raises(ValueError, match=r"^num_envs: 50000 environments of about \d+ bytes"):
        DiffDriveVectorEnv("DiffDriveWheels-v0", num_envs=50_000, problem="random_tracks")


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"lookahead": [2**64 - 1]}, "lookahead"),
        ({"lookahead": [-3]}, "lookahead: must be a non-negative integer"),
        ({"decision_ticks": -1}, "decision_ticks: must be a non-negative integer"),
        ({"decision_ticks": 10**12}, "decision_ticks: must be <="),
    ],
)
def test_integer_arguments_out_of_range(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("diffsim_env:DiffDriveWheels-v0", **kwargs)


def test_gymnasium_sync_vector_env_runs_through_autoresets():
    envs = gym.make_vec(
        "diffsim_env:DiffDriveGains-v0",
        num_envs=2,
        vectorization_mode="sync",
        problem="feasible",
        decision_ticks=50,
    )
    first, _ = envs.reset(seed=0)
    starts, ends = [first], []
    for i in range(40):  # 11 steps an episode: several autoresets with large derived seeds
        obs, reward, terminated, truncated, _ = envs.step(np.zeros((2, 7), np.float32))
        assert np.isfinite(obs).all() and np.isfinite(reward).all()
        assert not terminated.any()
        if truncated.any():
            assert truncated.all()
            ends.append(i)
        elif i and i - 1 in ends:  # the next-step autoreset: a new episode, no reward
            assert (reward == 0).all()
            starts.append(obs)
        else:
            assert (reward < 0).all()
    envs.close()
    # 500 ticks at 50 a decision: the 11th step truncates, the 12th starts the next episode.
    assert ends == [10, 22, 34]
    # Each episode is a new draw (its own derived seed), in each sub-environment.
    for a, b in itertools.combinations(starts, 2):
        assert not np.allclose(a, b)


def test_the_agent_observes_the_estimate_the_controller_uses_next():
    env = gym.make("diffsim_env:DiffDriveWheels-v0", problem="feasible", residual=True).unwrapped
    env._core.enable_log()
    obs, _ = env.reset(seed=3)
    seen = [obs]
    for _ in range(30):
        obs, *_ = env.step(np.zeros(2, np.float32))
        seen.append(obs)
    log = env._core.log()
    for k, o in enumerate(seen[:-1]):
        # Observation before tick k: the estimate and reference the controller used at tick k.
        th = log["est_theta"][k]
        dx, dy = log["ref_x"][k] - log["est_x"][k], log["ref_y"][k] - log["est_y"][k]
        ex = math.cos(th) * dx + math.sin(th) * dy
        ey = -math.sin(th) * dx + math.cos(th) * dy
        assert o[0] == pytest.approx(ex, abs=1e-6) and o[1] == pytest.approx(ey, abs=1e-6), k
        assert o[6] == pytest.approx(log["ur_hat"][k] / 150.0, abs=1e-6)


def test_crashing_is_never_cheaper_than_driving_on():
    kw = {"problem": "obstacles", "reward_scale": 100.0, "collision_penalty": 1.0}
    env = gym.make("diffsim_env:DiffDriveWheels-v0", **kw).unwrapped
    env._core.enable_log()
    env.reset(seed=0)
    while True:
        _, r, term, trunc, info = env.step(np.ones(2, np.float32))
        if term or trunc:
            break
    assert term and info["collided"]
    c_last = env._core.log()["cost"][-1]
    left = load_problem("obstacles").n_ticks - info["ticks"]
    assert left > 0
    # The step's own tick, the fixed penalty, and the skipped ticks at the last tick's cost.
    assert r == pytest.approx(-100.0 * c_last - 1.0 - 100.0 * c_last * left, rel=1e-12)


def test_randomized_start_heading_keeps_the_estimator_offset():
    d = load_problem("random_tracks").to_dict()
    d["estimator"]["start"] = [0.1, -0.05, 0.2]
    d["randomize"]["start_heading"] = [0.5, 0.5]
    ep = load_problem(d).episode(1).to_dict()
    assert ep["start"][2] == 0.5
    assert ep["estimator"]["start"] == pytest.approx([0.1, -0.05, 0.7])


def test_tune_seed_range_and_bad_run_config(tmp_path):
    pytest.importorskip("optuna")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "diffsim_env",
            "tune",
            "--seed",
            str(2**40),
            "--output",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "--seed must be in [0, 2**32)" in r.stderr
    pytest.importorskip("stable_baselines3")
    (tmp_path / "model.zip").write_bytes(b"not a model")
    (tmp_path / "config.yaml").write_text("algo: [PPO\n")
    r = subprocess.run(
        [sys.executable, "-m", "diffsim_env", "evaluate", "--model", str(tmp_path / "model.zip")],
        capture_output=True,
        text=True,
    )
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert r.returncode == 2 and len(lines) == 1 and "not valid YAML" in lines[0], r.stderr


def test_metrics_cover_the_documented_ticks():
    # The cost pairs the pose after tick k with the reference of tick k (as the established
    # implementation's logs do); the episode has round(sim_time/dt) + 1 ticks.
    sim = Simulator("ideal", seed=0)
    m = sim.run()
    log = sim.log()
    assert m["ticks"] == 501 == len(log["k"])
    assert log["ref_idx"][0] == 0 and log["t"][-1] == pytest.approx(5.0)
    assert diffsim_env.load_problem("ideal").n_ticks == 501

"""Task and domain randomization (the `randomize:` section)."""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import diffsim_env
from diffsim_env import Simulator, batch_rollout, load_problem, with_randomize

BASE = load_problem("random_tracks")
RZ = BASE.to_dict()["randomize"]


def test_same_seed_same_task_other_seed_other_task():
    a, b, c = BASE.episode(7), BASE.episode(7), BASE.episode(8)
    assert a == b and a.to_dict() == b.to_dict()
    assert a != c
    for name in ("x", "y", "theta"):
        assert np.array_equal(a.reference()[name], b.reference()[name])
    # The simulator, the env and the batch all use the seed's task.
    sim = Simulator("random_tracks", seed=7)
    assert sim.problem == a
    env = gym.make("diffsim_env:DiffDriveGains-v0", problem="random_tracks").unwrapped
    env.reset(seed=7)
    assert env.episode_problem == a
    assert batch_rollout(BASE, BASE.gains, [7])["ticks"][0, 0] == a.n_ticks


@pytest.mark.parametrize("seed", range(0, 400, 2))
def test_tasks_stay_within_their_ranges_and_are_feasible(seed):
    p = BASE.episode(seed)
    d = p.to_dict()
    assert "randomize" not in d
    est, rob = d["estimator"], d["robot"]
    base = BASE.to_dict()
    lo, hi = RZ["robot"]["wheel_radius"]
    assert lo * est["wheel_radius"] <= rob["wheel_radius"] <= hi * est["wheel_radius"]
    lo, hi = RZ["robot"]["base_diameter"]
    assert lo * est["base_diameter"] <= rob["base_diameter"] <= hi * est["base_diameter"]
    for k in ("slip_r", "slip_l"):
        assert RZ["robot"]["slip"][0] <= rob[k] <= RZ["robot"]["slip"][1]
    assert (
        RZ["robot"]["time_constant"][0] <= rob["time_constant"] <= RZ["robot"]["time_constant"][1]
    )
    k = est["noise_pos"] / base["estimator"]["noise_pos"]
    assert RZ["noise"][0] - 1e-12 <= k <= RZ["noise"][1] + 1e-12
    assert math.isclose(est["noise_angle"] / base["estimator"]["noise_angle"], k, rel_tol=1e-9)
    assert RZ["start_heading"][0] <= d["start"][2] <= RZ["start_heading"][1]
    wps = d["planner"]["waypoints"]
    assert RZ["track"]["waypoints"][0] <= len(wps) <= RZ["track"]["waypoints"][1]
    env = d["environment"]
    margin = RZ["track"]["margin"]
    for x, y, *_ in [*wps, d["goal"]]:
        assert env["min"][0] + margin <= x <= env["max"][0] - margin
        assert env["min"][1] + margin <= y <= env["max"][1] - margin
    assert math.isclose(d["sim_time"], d["planner"]["time"] + RZ["track"]["settle"], abs_tol=1e-9)

    # Finite, inside the bounds, and feasible: the wheel speed the reference needs,
    # v (1 + |kappa| L / 2) / r, stays within `speed` of the limit (up to sampling).
    r = p.reference()
    for name, col in r.items():
        assert np.all(np.isfinite(col)), name
    radius = p.robot_radius
    assert np.all(r["x"] - radius >= env["min"][0]) and np.all(r["x"] + radius <= env["max"][0])
    assert np.all(r["y"] - radius >= env["min"][1]) and np.all(r["y"] + radius <= env["max"][1])
    need = r["v"] * (1 + np.abs(r["kappa"]) * rob["base_diameter"] / 2) / rob["wheel_radius"]
    assert need.max() <= RZ["track"]["speed"] * rob["max_wheel_speed"] * (1 + 1e-9)


def test_overrides_from_env_kwargs():
    off = with_randomize(BASE, False)
    assert not off.randomized and off.episode(3) == off
    only_noise = with_randomize(BASE, {"track": None, "start_heading": None, "robot": None})
    assert only_noise.episode(3).to_dict()["planner"] == BASE.to_dict()["planner"]
    env = gym.make(
        "diffsim_env:DiffDriveWheels-v0", problem="feasible", randomize={"noise": [2.0, 2.0]}
    )
    env.reset(seed=0)
    d = env.unwrapped.episode_problem.to_dict()
    assert d["estimator"]["noise_pos"] == pytest.approx(2 * 0.01)
    venv = diffsim_env.DiffDriveVectorEnv(
        "DiffDriveWheels-v0", num_envs=2, problem="random_tracks", randomize=False
    )
    assert not venv.problem.randomized


@pytest.mark.parametrize(
    ("randomize", "field"),
    [
        ({"robot": {"slip": [0.3, 0.1]}}, "randomize.robot.slip: min must be <= max"),
        ({"robot": {"slip": [0.0, 1.0]}}, "randomize.robot.slip: must be in [0, 1)"),
        ({"robot": {"wheel_radius": [0.0, 1.0]}}, "randomize.robot.wheel_radius: must be > 0"),
        ({"noise": [-1.0, 1.0]}, "randomize.noise: must be >= 0"),
        ({"noise": [1.0]}, "randomize.noise: expected a range"),
        ({"start_heading": [1.0, float("nan")]}, "randomize.start_heading: must be a finite"),
        ({"track": {"waypoints": [4, 2]}}, "randomize.track.waypoints: min must be <= max"),
        ({"track": {"spread": 1.5}}, "randomize.track.spread: must be <= 1"),
        ({"track": {"speed": 0.0}}, "randomize.track.speed: must be > 0"),
        ({"track": {"margin": 3.0}}, "randomize.track.margin: leaves no room"),
        ({"track": {"sped": 0.5}}, "randomize.track.sped: unknown key"),
        ({"wind": [0, 1]}, "randomize.wind: unknown key"),
    ],
)
def test_bad_randomize_sections_name_the_field(randomize, field):
    with pytest.raises(ValueError) as e:
        with_randomize(BASE, randomize)
    assert str(e.value).startswith(field), str(e.value)


def test_vector_sub_envs_draw_the_single_env_tasks():
    n = 3
    venv = diffsim_env.DiffDriveVectorEnv("DiffDriveGains-v0", num_envs=n, problem="random_tracks")
    obs, _ = venv.reset(seed=40)
    for i in range(n):
        env = gym.make("diffsim_env:DiffDriveGains-v0", problem="random_tracks")
        o, _ = env.reset(seed=40 + i)
        assert np.array_equal(o, obs[i])
    a = np.zeros((n, 7), np.float32)
    for _ in range(30):
        obs, *_ = venv.step(a)
    for i in range(n):
        env = gym.make("diffsim_env:DiffDriveGains-v0", problem="random_tracks")
        o, _ = env.reset(seed=40 + i)
        for _ in range(30):
            o, *_ = env.step(a[i])
        assert np.array_equal(o, obs[i])


def _turn_limit(p) -> float:
    """The heading step a random track may take per tick: `speed` of the robot's turn limit."""
    return RZ["track"]["speed"] * p.feasibility()["heading_step_limit"]


def test_no_track_turns_faster_than_its_limit_over_many_seeds():
    # 20,000 fresh seeds (the rule was drawn up on others); before it, 0.12% to 0.18% of
    # random_tracks' tasks reversed through a cusp, a heading step of about pi.
    worst = 0.0
    for seed in range(20_000_000_000, 20_000_020_000):
        p = BASE.episode(seed)
        f = p.feasibility()
        assert f["heading_step"] <= _turn_limit(p), (seed, f)
        worst = max(worst, f["heading_step"] / _turn_limit(p))
    assert 0.9 < worst <= 1.0  # the rule binds near its limit (0.999 on these seeds)


def test_the_known_cusp_seeds_now_draw_another_track():
    table = np.loadtxt(
        Path(__file__).parent / "data/cusp_seeds.csv", delimiter=",", skiprows=1, dtype=object
    )
    assert len(table) == 10
    for seed, gx, gy in table:
        p = BASE.episode(int(seed))
        goal = p.to_dict()["goal"]
        assert (goal[0], goal[1]) != (float(gx), float(gy)), seed
        f = p.feasibility()
        assert f["heading_step"] <= _turn_limit(p) and not f["turns_too_fast"], (seed, f)
        v = p.reference()["v"]
        # No dip towards zero between the start ramp and the final stop.
        before, after = np.maximum.accumulate(v), np.maximum.accumulate(v[::-1])[::-1]
        assert np.all(v >= 0.02 * np.minimum(before, after)), seed

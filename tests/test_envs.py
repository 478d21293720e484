"""The Gymnasium environments."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import diffsim_env
from diffsim_env import Simulator

IDS = ["diffsim_env:DiffDriveWheels-v0", "diffsim_env:DiffDriveGains-v0"]


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_check_env(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_sb3_check_env(env_id):
    sb3_env_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make(env_id)
    sb3_env_checker.check_env(env, warn=True)
    env.close()


@pytest.mark.parametrize("env_id", [*IDS, "diffsim_env:DiffDriveWheels-v0:residual"])
def test_make_in_a_fresh_interpreter(env_id):
    kwargs = ""
    if env_id.endswith(":residual"):
        env_id, kwargs = env_id.rsplit(":", 1)[0], "residual=True"
    code = (
        "import gymnasium as gym\n"
        f"env = gym.make({env_id!r}, {kwargs})\n"
        "obs, info = env.reset(seed=1)\n"
        "obs, r, term, trunc, info = env.step(env.action_space.sample())\n"
        "print(obs.shape, type(r).__name__)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "float" in out.stdout


def rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, r, term, trunc, _info = env.step(a)
        out.append(obs)
        out.append(np.array([r], dtype=np.float32))
        if term or trunc:
            break
    return np.concatenate(out)


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_episode(env_id):
    env = gym.make(env_id)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(60, env.action_space.shape[0])).astype(np.float32)
    a = rollout(env, 5, actions)
    b = rollout(env, 5, actions)
    c = rollout(env, 6, actions)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    # reset() without a seed continues the seed's sequence deterministically.
    env.reset(seed=5)
    o1, _ = env.reset()
    env.reset(seed=5)
    o2, _ = env.reset()
    assert np.array_equal(o1, o2)
    env.close()


def run_to_end(env, action, seed):
    env.reset(seed=seed)
    total, steps = 0.0, 0
    while True:
        _, r, term, trunc, info = env.step(action)
        total += r
        steps += 1
        if term or trunc:
            return total, steps, term, trunc, info


def test_zero_gain_action_is_the_problem_controller():
    env = gym.make("diffsim_env:DiffDriveGains-v0", problem="feasible")
    total, steps, term, trunc, info = run_to_end(env, np.zeros(7, np.float32), 3)
    expect = Simulator("feasible", seed=3).run()
    assert trunc and not term
    assert steps == int(np.ceil(501 / 10))
    for k in ("tracking_cost", "rms_pos", "rms_heading", "final_error", "collided", "ticks"):
        assert info[k] == expect[k], k
    assert np.isclose(total, -expect["tracking_cost"] * expect["ticks"], rtol=1e-12)
    gains = env.unwrapped.gains_for(np.zeros(7))
    assert gains == load_gains("feasible")
    low, high = env.unwrapped.gain_bounds
    assert env.unwrapped.gains_for(np.ones(7)) == high
    assert env.unwrapped.gains_for(-np.ones(7)) == low


def load_gains(name):
    return diffsim_env.load_problem(name).gains


def test_zero_residual_is_the_controller():
    env = gym.make("diffsim_env:DiffDriveWheels-v0", problem="empty", residual=True)
    _, steps, _, _, info = run_to_end(env, np.zeros(2, np.float32), 8)
    assert steps == 501
    expect = Simulator("empty", seed=8).run()
    assert info["tracking_cost"] == expect["tracking_cost"]


def test_wheel_actions_drive_the_robot():
    env = gym.make("diffsim_env:DiffDriveWheels-v0", problem="ideal")
    env.reset(seed=0)
    for _ in range(100):
        obs, *_ = env.step(np.array([0.5, 0.5], np.float32))
    x, y, th = env.unwrapped.pose
    # 0.5 * 150 rad/s * 0.015 m = 1.125 m/s for ~1 s
    assert 1.0 < x < 1.2 and abs(y) < 1e-9 and th == 0.0
    assert np.isclose(obs[6], 0.5, atol=1e-6) and np.isclose(obs[7], 0.5, atol=1e-6)


def test_collision_terminates_with_penalty():
    env = gym.make("diffsim_env:DiffDriveWheels-v0", problem="obstacles", collision_penalty=25.0)
    total, _steps, term, trunc, info = run_to_end(env, np.array([1.0, 1.0], np.float32), 0)
    assert term and not trunc and info["collided"]
    assert total < -25.0
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, np.float32))


@pytest.mark.parametrize(
    "action",
    [
        np.array([np.nan, 0.0], np.float32),
        np.array([0.0, np.inf]),
        np.zeros(3, np.float32),
        np.zeros((1, 2), np.float32),
        np.zeros((2, 1)),
        [0.1],
        "ab",
        None,
    ],
)
def test_bad_actions_raise_value_error(action):
    env = gym.make("diffsim_env:DiffDriveWheels-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)


def test_action_dtypes_and_clipping():
    env = gym.make("diffsim_env:DiffDriveWheels-v0", problem="ideal").unwrapped
    outs = []
    for a in (np.array([0.3, -0.2], np.float32), np.array([0.3, -0.2]), [0.3, -0.2], (0.3, -0.2)):
        env.reset(seed=0)
        outs.append(env.step(a)[0])
    # float64 0.3 rounds to the same float32 as 0.3f
    assert all(np.array_equal(outs[0], o) for o in outs)
    env.reset(seed=0)
    a = env.step(np.array([5.0, -5.0], np.float32))[0]
    env.reset(seed=0)
    b = env.step(np.array([1.0, -1.0], np.float32))[0]
    assert np.array_equal(a, b)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"decision_ticks": 0}, "decision_ticks"),
        ({"reward_scale": 0.0}, "reward_scale"),
        ({"reward_scale": float("nan")}, "reward_scale"),
        ({"action_penalty": -1.0}, "action_penalty"),
        ({"collision_penalty": -1.0}, "collision_penalty"),
        ({"gain_low": [0.0] * 6}, "gain_low"),
        ({"gain_low": [10.0] * 7}, "gain_bounds"),
        ({"render_mode": "video"}, "render_mode"),
        ({"problem": "nope"}, "problem"),
    ],
)
def test_bad_constructor_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make("diffsim_env:DiffDriveGains-v0", **kwargs)


def test_observation_columns():
    env = gym.make("diffsim_env:DiffDriveGains-v0", problem="ideal").unwrapped
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs.shape == (22,)
    assert env.observation_space.contains(obs)
    assert abs(obs[0]) < 1e-6 and abs(obs[1]) < 1e-6 and np.isclose(obs[3], 1.0)
    assert obs[14] == 1.0  # all of the episode left
    # The gains as the action that sets them: 0 at the problem's gains ...
    g0 = np.array(env.gains)
    low, high = map(np.array, env.gain_bounds)
    assert np.allclose(low, g0 / 16) and np.allclose(high, g0 * 16)  # the default bounds
    assert np.all(obs[15:] == 0.0)
    # ... and on the log scale after an action: a = 0.5 is the geometric mean of g0 and high.
    obs, *_ = env.step(np.array([0.5, -0.5, 1.0, -1.0, 0.25, 0.0, 0.75], np.float32))
    g = np.array(env.gains)
    assert np.allclose(g[:2], [np.sqrt(g0[0] * high[0]), np.sqrt(g0[1] * low[1])], rtol=1e-12)
    assert g[2] == high[2] and g[3] == low[3] and g[5] == g0[5]
    assert np.allclose(obs[15:], [0.5, -0.5, 1.0, -1.0, 0.25, 0.0, 0.75], atol=1e-6)


@pytest.mark.parametrize("env_id", IDS)
def test_render_rgb_array(env_id):
    env = gym.make(env_id, render_mode="rgb_array", problem="obstacles")
    env.reset(seed=0)
    f0 = env.render()
    for _ in range(5):
        env.step(env.action_space.sample())
    f1 = env.render()
    assert f0.dtype == np.uint8 and f0.ndim == 3 and f0.shape[2] == 3
    assert f0.shape == f1.shape
    assert len(np.unique(f0.reshape(-1, 3), axis=0)) > 10
    env.close()


def test_decision_ticks_span_ticks():
    env = gym.make("diffsim_env:DiffDriveWheels-v0", problem="ideal", decision_ticks=7).unwrapped
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))
    assert env._core.k == 7


@pytest.mark.parametrize("env_id", ["DiffDriveWheels-v0", "DiffDriveGains-v0"])
def test_unbounded_observations_are_bounded_by_infinity(env_id):
    import warnings

    from gymnasium.wrappers import DtypeObservation

    env = gym.make(f"diffsim_env:{env_id}", problem="random_tracks")
    space = env.observation_space
    # x_e, y_e are unbounded, sin and cos of the heading error within [-1, 1].
    assert np.isposinf(space.high[0]) and np.isneginf(space.low[1])
    assert space.low[2] == -1.0 and space.high[3] == 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # "overflow encountered in cast" with float32's max
        wrapped = DtypeObservation(env, np.float64)
        obs, _ = wrapped.reset(seed=0)
    assert obs.dtype == np.float64 and wrapped.observation_space.contains(obs)
    assert np.isposinf(wrapped.observation_space.high[0])

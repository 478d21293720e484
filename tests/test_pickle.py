"""Pickling and deep copies: every object continues the same episode, bit for bit, after a
round trip mid-episode; and the clients that ship environments to worker processes
(Gymnasium's AsyncVectorEnv, stable-baselines3's SubprocVecEnv)."""

from __future__ import annotations

import copy
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AsyncVectorEnv, AutoresetMode

import diffsim_env
from diffsim_env import DiffDriveVectorEnv, Simulator

IDS = ["diffsim_env:DiffDriveWheels-v0", "diffsim_env:DiffDriveGains-v0"]
ROUND_TRIPS = {
    "pickle": lambda x: pickle.loads(pickle.dumps(x)),
    "deepcopy": copy.deepcopy,
}


def actions(space: gym.Space, n: int, seed: int = 0) -> list[np.ndarray]:
    space = copy.deepcopy(space)
    space.seed(seed)
    return [space.sample() for _ in range(n)]


@pytest.mark.parametrize("name", diffsim_env.bundled_problems())
def test_problem_round_trip_is_the_same_problem(name):
    p = diffsim_env.load_problem(name)
    problems = [p, p.with_gains([1, 2, 3, 0.5, 0.5, 0.1, 0.1])]
    if p.randomized:
        problems += [p.episode(s) for s in (0, 7, 2**63 + 5)]
    for q in problems:
        for rt in ROUND_TRIPS.values():
            r = rt(q)
            assert r == q and r.to_yaml() == q.to_yaml()
            ref_q, ref_r = q.reference(), r.reference()
            assert all(np.array_equal(ref_q[k], ref_r[k]) for k in ref_q)
            # Same problem, same episode: a whole run is bit for bit the same.
            assert Simulator(r, seed=3).run() == Simulator(q, seed=3).run()


@pytest.mark.parametrize("rt", ROUND_TRIPS)
def test_simulator_continues_the_same_episode(rt):
    sim = Simulator("random_tracks", seed=5)
    sim.reset(seed=9)  # the episode of seed 9, after a reset that keeps the gains
    for i in range(40):
        sim.tick((3.0, -2.0) if i % 2 else None, residual=i % 3 == 0)
    sim.set_gains([4, 4, 3, 0.3, 0.3, 0.1, 0.1])
    for _ in range(10):
        sim.tick(np.array([1.5, 2.5], dtype=np.float32))
    copied = ROUND_TRIPS[rt](sim)
    assert copied.k == sim.k == 50 and copied.seed == 9
    assert copied.gains == sim.gains and copied.pose == sim.pose
    for _ in range(30):
        assert copied.tick() == sim.tick()
    assert copied.run() == sim.run()
    log, log2 = sim.log(), copied.log()
    assert all(np.array_equal(log[k], log2[k]) for k in log)
    # After the end, a copy is still exact (and done).
    again = ROUND_TRIPS[rt](sim)
    assert again.done and again.metrics() == sim.metrics()


def _continue(a, b, acts):
    """Step both envs with the same actions until an episode ends; returns the steps."""
    for i, act in enumerate(acts):
        ra, rb = a.step(act), b.step(act)
        np.testing.assert_array_equal(ra[0], rb[0])
        assert ra[1:] == rb[1:]
        if ra[2] or ra[3]:
            return i + 1
    return len(acts)


def _continue_vector(a, b, acts) -> int:
    """Step both vector envs with the same actions, their steps the same; returns how many
    sub-environment episodes ended."""
    ends = 0
    for act in acts:
        ra, rb = a.step(act), b.step(act)
        for x, y in zip(ra[:4], rb[:4], strict=True):
            np.testing.assert_array_equal(x, y)
        assert ra[4].keys() == rb[4].keys()
        ends += int((ra[2] | ra[3]).sum())
    return ends


@pytest.mark.parametrize("rt", ROUND_TRIPS)
@pytest.mark.parametrize("wrapped", [True, False], ids=["make", "unwrapped"])
@pytest.mark.parametrize(
    ("env_id", "kwargs"),
    [
        (IDS[0], {"problem": "obstacles"}),
        (IDS[0], {"problem": "random_tracks", "residual": True, "action_penalty": 0.1}),
        (IDS[1], {"problem": "random_tracks", "decision_ticks": 5}),
    ],
)
def test_env_round_trip_mid_episode(env_id, kwargs, wrapped, rt):
    env = gym.make(env_id, **kwargs)
    if not wrapped:
        env = env.unwrapped
    env.reset(seed=21)
    env.reset()  # the second episode of the sequence
    for act in actions(env.action_space, 23, seed=1):
        env.step(act)
    copied = ROUND_TRIPS[rt](env)
    assert type(copied) is type(env)
    # The original and its copy go on with the same actions to the episode's end.
    steps = _continue(env, copied, actions(env.action_space, 2000, seed=2))
    assert steps > 1
    # Both continue the seed sequence identically after the episode.
    obs_a, _ = env.reset()
    obs_b, _ = copied.reset()
    np.testing.assert_array_equal(obs_a, obs_b)
    _continue(env, copied, actions(env.action_space, 50, seed=3))


def test_a_rendering_env_pickles_without_its_window():
    env = gym.make(IDS[0], render_mode="rgb_array")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    frame = env.render()
    copied = pickle.loads(pickle.dumps(env))
    np.testing.assert_array_equal(copied.render(), frame)
    env.close()
    copied.close()


@pytest.mark.parametrize("rt", ROUND_TRIPS)
@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize("env_id", IDS)
def test_vector_env_round_trip_mid_episode(env_id, mode, rt):
    # 300 sub-environments: the batch steps (and replays) in parallel.
    envs = DiffDriveVectorEnv(
        env_id, num_envs=300, problem="random_tracks", decision_ticks=3, autoreset_mode=mode
    )
    envs.reset(seed=4)
    for act in actions(envs.action_space, 150, seed=5):
        envs.step(act)
    copied = ROUND_TRIPS[rt](envs)
    np.testing.assert_array_equal(copied.episode_seeds, envs.episode_seeds)
    ended = _continue_vector(envs, copied, actions(envs.action_space, 200, seed=6))
    assert ended > 0  # the copies went across episode ends too
    np.testing.assert_array_equal(copied.episode_seeds, envs.episode_seeds)


def test_sb3_vec_env_round_trip():
    from diffsim_env.sb3 import DiffDriveVecEnv

    venv = DiffDriveVecEnv("DiffDriveGains-v0", num_envs=4, problem="random_tracks", seed=2)
    venv.reset()
    acts = actions(gym.spaces.Box(-1, 1, (4, 7), np.float32), 80, seed=0)
    for a in acts[:30]:
        venv.step(a)
    copied = pickle.loads(pickle.dumps(venv))
    for a in acts[30:]:
        (o1, r1, d1, i1), (o2, r2, d2, i2) = venv.step(a), copied.step(a)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        assert [sorted(i) for i in i1] == [sorted(i) for i in i2]


def _fresh(env_id):
    return lambda: gym.make(env_id, problem="random_tracks", decision_ticks=10)


@pytest.mark.parametrize("copy_obs", [True, False], ids=["copy", "no-copy"])
@pytest.mark.parametrize("env_id", IDS)
def test_async_vector_env_with_shared_memory(env_id, copy_obs):
    # The workers receive a pickled env *mid-episode* and must go on exactly as the local one.
    local = gym.make(env_id, problem="random_tracks", decision_ticks=10)
    local.reset(seed=8)
    for act in actions(local.action_space, 12, seed=0):
        local.step(act)
    shipped = [copy.deepcopy(local), copy.deepcopy(local)]
    # Each factory call returns its own copy: AsyncVectorEnv calls the first factory once in
    # this process for the spaces and closes what it got, and a closed env stays closed.
    envs = AsyncVectorEnv(
        [lambda e=e: copy.deepcopy(e) for e in shipped],
        shared_memory=True,
        copy=copy_obs,
        context="spawn",
    )
    try:
        acts = actions(local.action_space, 200, seed=1)
        for act in acts:
            obs, rew, term, trunc, infos = envs.step(np.stack([act, act]))
            assert term.tolist() == [term[0]] * 2 and trunc.tolist() == [trunc[0]] * 2
            o, r, te, tr, info = local.step(act)
            np.testing.assert_array_equal(obs[0], o)
            np.testing.assert_array_equal(obs[1], o)
            assert rew.tolist() == [r, r]
            if te or tr:
                # The episode's metrics arrive with their masks; both workers agree.
                assert infos["_tracking_cost"].all()
                assert infos["tracking_cost"].tolist() == [info["tracking_cost"]] * 2
                break
        else:
            pytest.fail("no episode ended")
        # Across the episode end: a fresh vector env of the same seeds (autoreset and all).
        fresh = AsyncVectorEnv([_fresh(env_id)] * 2, shared_memory=True, copy=copy_obs)
        ref = gym.vector.SyncVectorEnv([_fresh(env_id)] * 2)
        try:
            o1, _ = fresh.reset(seed=[3, 4])
            o2, _ = ref.reset(seed=[3, 4])
            np.testing.assert_array_equal(o1, o2)
            assert _continue_vector(fresh, ref, actions(fresh.action_space, 120, seed=2)) > 0
        finally:
            fresh.close()
            ref.close()
    finally:
        envs.close()


def test_sb3_subproc_vec_env():
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    # Mid-episode envs shipped to the worker processes, and the same in this process.
    def template(seed):
        env = gym.make(IDS[1], problem="random_tracks")
        env.reset(seed=seed)
        for act in actions(env.action_space, 7, seed=seed):
            env.step(act)
        return env

    shipped = [template(0), template(1)]
    sub = SubprocVecEnv([lambda e=e: e for e in shipped], start_method="spawn")
    dummy = DummyVecEnv([lambda e=e: copy.deepcopy(e) for e in shipped])
    try:
        dones = 0
        for act in actions(gym.spaces.Box(-1, 1, (2, 7), np.float32), 150, seed=3):
            (o1, r1, d1, i1), (o2, r2, d2, i2) = sub.step(act), dummy.step(act)
            np.testing.assert_array_equal(o1, o2)
            # DummyVecEnv keeps rewards in float32, SubprocVecEnv as the env returned them.
            np.testing.assert_array_equal(r1.astype(np.float32), r2)
            np.testing.assert_array_equal(d1, d2)
            for a, b in zip(i1, i2, strict=True):
                assert a.keys() == b.keys()
                if "terminal_observation" in a:
                    np.testing.assert_array_equal(
                        a["terminal_observation"], b["terminal_observation"]
                    )
            dones += int(d1.sum())
        assert dones >= 2  # both went across an episode end
    finally:
        sub.close()
        dummy.close()

"""The native vector environment, the SB3 adapter and batch_rollout."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import diffsim_env
from diffsim_env import DiffDriveVectorEnv, Simulator, batch_rollout

IDS = ["diffsim_env:DiffDriveWheels-v0", "diffsim_env:DiffDriveGains-v0"]


@pytest.mark.parametrize("env_id", IDS)
def test_make_vec_uses_the_native_vector_env(env_id):
    envs = gym.make_vec(env_id, num_envs=5)
    assert isinstance(envs.unwrapped, DiffDriveVectorEnv)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    single = gym.make(env_id)
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space
    obs, info = envs.reset(seed=3)
    assert obs.shape == (5, *single.observation_space.shape) and obs.dtype == np.float32
    assert envs.observation_space.contains(obs)
    assert info == {}  # reset's info has no key a step's lacks (torchrl reads them per step)
    assert list(envs.unwrapped.episode_seeds) == [3, 4, 5, 6, 7]
    actions = envs.action_space.sample()
    obs, rew, term, trunc, info = envs.step(actions)
    assert obs.shape == (5, single.observation_space.shape[0])
    assert rew.shape == (5,) and rew.dtype == np.float64
    assert term.dtype == np.bool_ and trunc.dtype == np.bool_
    assert envs.observation_space.contains(obs)
    envs.close()
    assert envs.closed


def single_trajectory(env_id, kwargs, seed, actions, mode):
    """What a single env does under a vector env's autoreset rules."""
    env = gym.make(env_id, **kwargs)
    obs, _ = env.reset(seed=seed)
    rows, pending = [], False
    for a in actions:
        final = None
        if mode == AutoresetMode.NEXT_STEP and pending:
            obs, _ = env.reset()
            r, te, tr, pending = 0.0, False, False, False
        else:
            obs, r, te, tr, info = env.step(a)
            if te or tr:
                if mode == AutoresetMode.SAME_STEP:
                    final = (obs, info)
                    obs, _ = env.reset()
                else:
                    pending = True
        rows.append((obs, r, te, tr, final))
    return rows


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
@pytest.mark.parametrize(
    ("env_id", "kwargs", "n"),
    [
        ("diffsim_env:DiffDriveWheels-v0", {"problem": "obstacles"}, 4),
        ("diffsim_env:DiffDriveGains-v0", {"problem": "feasible", "decision_ticks": 25}, 3),
        ("diffsim_env:DiffDriveWheels-v0", {"problem": "ideal", "residual": True}, 300),
    ],
)
def test_sub_envs_equal_single_envs_bit_for_bit(env_id, kwargs, n, mode):
    envs = gym.make_vec(env_id, num_envs=n, autoreset_mode=mode, **kwargs)
    # 300 envs exercise the parallel path (episodes do not end within 40 steps there).
    steps = 90 if n < 100 else 40
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, size=(steps, *envs.action_space.shape)).astype(np.float32)
    if kwargs.get("problem") == "obstacles":
        actions[:, :, :] = np.abs(actions)  # drive forward into things: episodes end early
    envs.reset(seed=10)
    out = [envs.step(actions[t]) for t in range(len(actions))]
    check = range(n) if n < 100 else [0, 1, 150, 299]
    for i in check:
        ref = single_trajectory(env_id, kwargs, 10 + i, actions[:, i], mode)
        for t, (obs, r, te, tr, final) in enumerate(ref):
            o, rew, term, trunc, info = out[t]
            assert np.array_equal(o[i], obs), (i, t)
            assert rew[i] == r and term[i] == te and trunc[i] == tr, (i, t)
            if mode == AutoresetMode.SAME_STEP:
                has_final = "final_obs" in info and info["_final_obs"][i]
                assert has_final == (final is not None), (i, t)
                if final is not None:
                    assert np.array_equal(info["final_obs"][i], final[0])
                    fi = info["final_info"]
                    assert fi["_tracking_cost"][i]
                    assert fi["tracking_cost"][i] == final[1]["tracking_cost"]
                    assert fi["collided"][i] == final[1]["collided"]
            elif te or tr:
                assert info["_tracking_cost"][i], (i, t)
    envs.close()


def test_episode_ends_reach_infos_and_seeds():
    envs = gym.make_vec("diffsim_env:DiffDriveWheels-v0", num_envs=2, problem="obstacles")
    envs.reset(seed=[7, 9])
    act = np.ones((2, 2), np.float32)
    ended = None
    for _ in range(800):
        _, _, term, _, info = envs.step(act)
        if term.any():
            ended = info
            break
    assert ended is not None
    i = int(np.flatnonzero(term)[0])
    assert ended["collided"][i] and ended["_collided"][i]
    expect_seed = 7 if i == 0 else 9
    sim = Simulator("obstacles", seed=expect_seed)
    for _ in range(int(ended["ticks"][i])):
        sim.tick((150.0, 150.0))
    assert sim.metrics()["tracking_cost"] == ended["tracking_cost"][i]


def test_disabled_autoreset_needs_reset_mask():
    envs = DiffDriveVectorEnv(
        "DiffDriveWheels-v0", num_envs=2, problem="obstacles", autoreset_mode="Disabled"
    )
    envs.reset(seed=0)
    act = np.ones((2, 2), np.float32)
    while True:
        _, _, term, trunc, _ = envs.step(act)
        if (term | trunc).any():
            break
    with pytest.raises(RuntimeError, match="reset it first"):
        envs.step(act)
    envs.reset(options={"reset_mask": term | trunc})
    envs.step(act)


@pytest.mark.parametrize(
    ("actions", "match"),
    [
        (np.zeros((3, 2), np.float32), "actions: expected shape"),
        (np.zeros((4, 3), np.float32), "actions: expected shape"),
        (np.zeros(8, np.float32), "actions: expected shape"),
        (np.full((4, 2), np.nan, np.float32), "actions: must be finite"),
        (np.array([["a", "b"]] * 4), "actions: expected a float array"),
    ],
)
def test_bad_actions(actions, match):
    envs = DiffDriveVectorEnv("DiffDriveWheels-v0", num_envs=4)
    envs.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        envs.step(actions)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"num_envs": 0}, "num_envs"),
        ({"env_id": "CartPole-v1"}, "env_id"),
        ({"autoreset_mode": "Sometimes"}, "Sometimes"),
        ({"env_id": "DiffDriveGains-v0", "residual": True}, "residual"),
    ],
)
def test_bad_vector_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DiffDriveVectorEnv(**{"num_envs": 2, **kwargs})


@pytest.mark.parametrize("seed", [[1, 2], [1, 2, 3, 4], -1, np.array([1.5, 2, 3])])
def test_bad_seeds(seed):
    envs = DiffDriveVectorEnv("DiffDriveWheels-v0", num_envs=3)
    with pytest.raises(ValueError, match="seed"):
        envs.reset(seed=seed)


def test_copy_false_returns_the_internal_buffers():
    envs = DiffDriveVectorEnv("DiffDriveWheels-v0", num_envs=2, copy=False)
    o1, _ = envs.reset(seed=0)
    o2, r2, te2, tr2, _ = envs.step(np.zeros((2, 2), np.float32))
    assert o1 is o2
    # As in Gymnasium's vector envs, copy is about the observations: rewards and flags are
    # new arrays every step, so that a buffer keeping them sees every episode's end.
    _, r3, te3, tr3, _ = envs.step(np.zeros((2, 2), np.float32))
    assert r2 is not r3 and te2 is not te3 and tr2 is not tr3
    envs = DiffDriveVectorEnv("DiffDriveWheels-v0", num_envs=2)
    o1, _ = envs.reset(seed=0)
    o2, *_ = envs.step(np.zeros((2, 2), np.float32))
    assert o1 is not o2


def test_steps_write_into_the_arrays_allocated_once():
    """The batch owns its output arrays: every step (serial or on the pool) writes into the
    same ones, and the core's count of ended episodes is what the flags say."""
    for n in (3, 2048):  # a step on the calling thread, and one split over the pool
        envs = DiffDriveVectorEnv("DiffDriveWheels-v0", num_envs=n, problem="ideal", copy=False)
        b = envs.unwrapped._b
        buffers = [id(x) for x in (b.obs, b.rewards, b.terminated, b.truncated)]
        obs, _ = envs.reset(seed=0)
        actions = np.full((n, 2), 0.2, np.float32)
        ends = 0
        for _ in range(520):  # past the end of the first episodes (501 ticks)
            out = envs.step(actions)
            assert [id(x) for x in (b.obs, b.rewards, b.terminated, b.truncated)] == buffers
            assert out[0] is b.obs  # copy=False: the observations are the buffer itself
            assert b.ended == int((out[2] | out[3]).sum())
            assert ("tracking_cost" in out[4]) == (b.ended > 0)
            ends += b.ended
        assert ends == n  # every sub-environment's first episode ended once
        assert out[0] is obs


def _step_in_child(envs, actions, steps, out):
    for _ in range(steps):
        obs = envs.step(actions)[0]
    np.save(out, obs)


def test_a_forked_child_steps_without_the_parents_helper_threads(tmp_path):
    """A child forked after the parent's steps ran on both cores has no helper threads: its
    steps run on its own thread and give the parent's observations."""
    import multiprocessing as mp

    n = 2048  # enough work per step to be split over the threads
    envs = DiffDriveVectorEnv("DiffDriveWheels-v0", num_envs=n, problem="empty")
    envs.reset(seed=0)
    actions = np.full((n, 2), 0.3, np.float32)
    for _ in range(20):
        envs.step(actions)
    child = mp.get_context("fork").Process(
        target=_step_in_child, args=(envs, actions, 30, tmp_path / "child.npy")
    )
    child.start()
    child.join(timeout=600)  # a hang guard only: the child's work is 30 steps
    if child.is_alive():
        child.kill()
    assert child.exitcode == 0
    for _ in range(30):
        obs = envs.step(actions)[0]
    np.testing.assert_array_equal(np.load(tmp_path / "child.npy"), obs)


def test_every_env_class_reads_the_one_settings_definition():
    from diffsim_env.envs import DiffDriveGainsEnv, DiffDriveWheelsEnv
    from diffsim_env.envs._base import SETTINGS
    from diffsim_env.sb3 import DiffDriveVecEnv

    # The core's list, each with the kind of value it takes.
    assert tuple(diffsim_env._core.EnvCore.settings_fields()) == SETTINGS
    kinds = dict(SETTINGS)
    assert len(kinds) == 9 and kinds["decision_ticks"] == "count" and kinds["gain_low"] == "reals7"
    given = {"decision_ticks": 3, "reward_scale": 2.0, "lookahead": [5]}
    for make in (
        lambda **kw: DiffDriveWheelsEnv(**kw),
        lambda **kw: DiffDriveGainsEnv(**kw),
        lambda **kw: DiffDriveVectorEnv("DiffDriveWheels-v0", num_envs=2, **kw),
        lambda **kw: DiffDriveVecEnv("DiffDriveGains-v0", num_envs=2, **kw),
    ):
        env = make(**given)
        core = getattr(env, "_core", None) or env._b.core
        assert core.obs_dim in (9 + 2, 16 + 2)  # one lookahead point
        with pytest.raises(TypeError, match="unexpected keyword argument 'reward_scal'"):
            make(reward_scal=1.0)
        with pytest.raises(TypeError, match="decision_ticks"):
            make(decision_ticks=1.5)
        with pytest.raises(ValueError, match="lookahead: must be a non-negative integer"):
            make(lookahead=[-1])
    # Each single environment takes its own settings only, as its signature did.
    with pytest.raises(TypeError, match="residual_scale"):
        DiffDriveGainsEnv(residual_scale=0.5)
    with pytest.raises(TypeError, match="gain_low"):
        DiffDriveWheelsEnv(gain_low=[1.0] * 7)
    with pytest.raises(ValueError, match="residual_scale: only residual actions"):
        DiffDriveVectorEnv("DiffDriveWheels-v0", num_envs=2, residual_scale=0.5)


# --- stable-baselines3 adapter ------------------------------------------------------------

sb3 = pytest.importorskip("stable_baselines3")


def test_sb3_adapter_equals_dummy_vec_env():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from diffsim_env.sb3 import DiffDriveVecEnv

    n = 3
    ours = DiffDriveVecEnv("DiffDriveWheels-v0", num_envs=n, problem="obstacles")
    ref = DummyVecEnv([lambda: gym.make("diffsim_env:DiffDriveWheels-v0", problem="obstacles")] * n)
    ours.seed(4)
    ref.seed(4)
    assert np.array_equal(ours.reset(), ref.reset())
    rng = np.random.default_rng(0)
    saw_done = 0
    for _ in range(700):
        a = np.abs(rng.uniform(-1, 1, size=(n, 2))).astype(np.float32)
        ours.step_async(a)
        ref.step_async(a)
        o1, r1, d1, i1 = ours.step_wait()
        o2, r2, d2, i2 = ref.step_wait()
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2) and np.array_equal(d1, d2)
        assert r1.dtype == r2.dtype and d1.dtype == d2.dtype
        for k in np.flatnonzero(d1):
            saw_done += 1
            assert np.array_equal(i1[k]["terminal_observation"], i2[k]["terminal_observation"])
            assert i1[k]["TimeLimit.truncated"] == i2[k].get("TimeLimit.truncated", False)
            assert i1[k]["tracking_cost"] == i2[k]["tracking_cost"]
    assert saw_done >= n


def test_sb3_wrappers_and_short_ppo_run():
    import torch
    from stable_baselines3.common.vec_env import VecCheckNan, VecMonitor, VecNormalize

    from diffsim_env.sb3 import DiffDriveVecEnv

    torch.set_num_threads(1)
    venv = DiffDriveVecEnv("DiffDriveGains-v0", num_envs=8, problem="feasible", seed=0)
    venv = VecNormalize(VecMonitor(VecCheckNan(venv, raise_exception=True)))
    model = sb3.PPO("MlpPolicy", venv, n_steps=64, batch_size=128, n_epochs=2, seed=0)
    model.learn(total_timesteps=2048)
    assert model.num_timesteps >= 2048
    assert len(model.ep_info_buffer) > 0  # episodes of 51 steps finished and were logged
    venv.close()


# --- batch_rollout -----------------------------------------------------------------------


def test_batch_rollout_equals_simulator_one_by_one():
    problem = diffsim_env.load_problem("feasible")
    g0 = np.array(problem.gains)
    gains = np.stack([g0, g0 * 1.5, g0 * 0.5])
    seeds = np.arange(20, 31)
    out = batch_rollout(problem, gains, seeds)
    # The core's metrics, then its two counts.
    assert list(out) == [*diffsim_env._core.metric_names(), "ticks", "mpc_fallbacks"]
    assert {"tracking_cost", "collided", "tracking_cost_legacy"} <= set(out)
    for name, arr in out.items():
        assert arr.shape == (3, 11), name
    assert out["collided"].dtype == np.bool_ and out["ticks"].dtype == np.int64
    for m in range(3):
        for r, s in enumerate(seeds):
            expect = Simulator(problem.with_gains(list(gains[m])), seed=int(s), log=False).run()
            for name in out:
                assert out[name][m, r] == expect[name], (name, m, s)
    # Knob rows are the gain rows of the geometric law: the keyword of before, the same bits.
    by_gains = batch_rollout(problem, gains=gains, seeds=seeds)
    by_knobs = batch_rollout(problem, knobs=gains, seeds=seeds)
    for name in out:
        assert np.array_equal(by_gains[name], out[name]), name
        assert np.array_equal(by_knobs[name], out[name]), name
    one = batch_rollout("feasible", g0, [5], threads=1)
    assert one["tracking_cost"].shape == (1, 1)
    assert one["tracking_cost"][0, 0] == Simulator("feasible", seed=5).run()["tracking_cost"]


@pytest.mark.parametrize(
    ("gains", "seeds", "match"),
    [
        (np.zeros((2, 6)), [1], r"knobs\[0\]: needs 7 values \(kx, ky, .*\), got 6"),
        (np.zeros((2, 2, 7)), [1], r"knobs: expected shape \(M, 7\)"),
        (np.full((1, 7), np.nan), [1], r"knobs\[0\]\.kx: must be a finite"),
        (-np.ones((1, 7)), [1], r"knobs\[0\]\.kx: must be >= 0"),
        (np.ones((1, 7)), [-1], "seeds"),
        (np.ones((1, 7)), [[1, 2]], "seeds"),
        (np.ones((1, 7)), [1.5], "seeds"),
    ],
)
def test_batch_rollout_bad_input(gains, seeds, match):
    with pytest.raises(ValueError, match=match):
        batch_rollout("feasible", gains, seeds)


def test_sb3_adapter_seeds_and_options_as_sb3_vec_envs():
    # seed(None) draws a seed (it returned [None, ...] and left the sequence unseeded), and
    # set_options reaches the next reset as DummyVecEnv passes it on (it was ignored).
    from diffsim_env.sb3 import DiffDriveVecEnv

    venv = DiffDriveVecEnv("DiffDriveWheels-v0", num_envs=2)
    np.random.seed(0)
    seeds = venv.seed()
    assert seeds[1] == seeds[0] + 1 and isinstance(seeds[0], int)
    first = venv.reset()
    venv.seed(seeds[0])
    assert np.array_equal(venv.reset(), first)
    venv.set_options({"mask": True})
    with pytest.raises(ValueError, match="options: unknown key 'mask'"):
        venv.reset()
    venv.reset()  # the options were for one reset


def test_a_seed_list_with_none_entries_seeds_the_others_as_gymnasium_does():
    envs = DiffDriveVectorEnv("DiffDriveWheels-v0", num_envs=3, problem="random_tracks")
    single = DiffDriveVectorEnv("DiffDriveWheels-v0", num_envs=3, problem="random_tracks")
    obs, _ = envs.reset(seed=[None, 7, None])
    ref, _ = single.reset(seed=[0, 7, 0])
    assert np.array_equal(obs[1], ref[1])  # the seeded one is seed 7's task
    assert envs.episode_seeds[1] == 7
    envs.reset(seed=[5, None, 6])  # None: the next of its own sequence
    single.reset(options={"reset_mask": np.array([False, True, False])})
    assert envs.episode_seeds[0] == 5 and envs.episode_seeds[2] == 6
    assert envs.episode_seeds[1] == single.episode_seeds[1] != 7
    with pytest.raises(ValueError, match="seed"):
        envs.reset(seed=[None, -1, None])

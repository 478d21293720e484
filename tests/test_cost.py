"""The tracking cost: the aligned definition (the default everywhere) and the legacy one,
pinned against a hand computation from a log, and the same number from every way of
running an episode."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from diffsim_env import Simulator, batch_rollout, load_problem


def wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def hand_errors(log: dict[str, np.ndarray], rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-tick squared position and heading errors of the pose after tick k against the
    logged reference of row ``rows[k]``."""
    x, y, th = log["x"], log["y"], log["theta"]
    rx, ry, rth = log["ref_x"][rows], log["ref_y"][rows], log["ref_theta"][rows]
    return (x - rx) ** 2 + (y - ry) ** 2, wrap(th - rth) ** 2


@pytest.mark.parametrize("name", ["random_tracks", "feasible", "empty"])
def test_both_costs_match_a_hand_computation_from_the_log(name):
    sim = Simulator(name, seed=3)
    m = sim.run()
    log = sim.log()
    k = np.arange(m["ticks"])
    # Aligned: the reference row min(k + 1, last). The reference of the last tick's time is in
    # the log because these plans end before sim_time (the last sample then repeats).
    pos2, head2 = hand_errors(log, np.minimum(k + 1, k[-1]))
    assert m["tracking_cost"] == pytest.approx((pos2 + head2).mean(), rel=1e-9)
    assert m["rms_pos"] == pytest.approx(np.sqrt(pos2.mean()), rel=1e-9)
    assert m["rms_heading"] == pytest.approx(np.sqrt(head2.mean()), rel=1e-9)
    assert np.allclose(log["cost"], pos2 + head2, rtol=1e-9, atol=1e-15)
    # Legacy: row k, the reference the controller used at tick k.
    lpos2, lhead2 = hand_errors(log, k)
    assert m["tracking_cost_legacy"] == pytest.approx((lpos2 + lhead2).mean(), rel=1e-9)
    assert np.allclose(log["cost_legacy"], lpos2 + lhead2, rtol=1e-9, atol=1e-15)
    # The two pairings are different numbers (a test that could not tell them apart would be
    # worthless).
    assert abs(m["tracking_cost"] - m["tracking_cost_legacy"]) > 1e-3 * m["tracking_cost"]


def test_aligned_cost_agrees_across_simulator_batch_and_environments():
    problem = load_problem("random_tracks_tuned")
    seeds = [11, 12, 13]
    gains = np.array([problem.gains])
    batch = batch_rollout(problem, gains, np.array(seeds, dtype=np.uint64))
    for i, s in enumerate(seeds):
        sim = Simulator(problem, seed=s, log=False)
        m = sim.run()
        assert batch["tracking_cost"][0, i] == m["tracking_cost"]
        assert batch["tracking_cost_legacy"][0, i] == m["tracking_cost_legacy"]
        # The environments with action 0 run the problem's controller: the same episode.
        for env_id, kwargs, act in (
            ("diffsim_env:DiffDriveGains-v0", {}, np.zeros(7, np.float32)),
            ("diffsim_env:DiffDriveWheels-v0", {"residual": True}, np.zeros(2, np.float32)),
        ):
            env = gym.make(env_id, problem=problem, **kwargs)
            env.reset(seed=s)
            ret = 0.0
            while True:
                _, r, term, trunc, info = env.step(act)
                ret += r
                if term or trunc:
                    break
            assert info["tracking_cost"] == m["tracking_cost"]
            assert info["tracking_cost_legacy"] == m["tracking_cost_legacy"]
            # The reward is minus the summed aligned cost.
            assert ret == pytest.approx(-m["tracking_cost"] * m["ticks"], rel=1e-9)


def test_aligned_pairing_does_not_pay_for_lagging():
    """A controller that tracks well is charged less by the aligned cost than by the legacy
    pairing, which compares the pose with the reference one tick older."""
    tuned = load_problem("random_tracks_tuned")
    out = batch_rollout(tuned, np.array([tuned.gains]), np.arange(200, dtype=np.uint64))
    assert out["tracking_cost"].mean() < 0.7 * out["tracking_cost_legacy"].mean()
    given = load_problem("random_tracks")
    out = batch_rollout(given, np.array([given.gains]), np.arange(200, dtype=np.uint64))
    assert out["tracking_cost"].mean() > 1.3 * out["tracking_cost_legacy"].mean()


def test_baseline_reward_subtracts_the_problems_controller():
    kw = {"problem": "random_tracks_tuned", "residual": True}
    plain = gym.make("diffsim_env:DiffDriveWheels-v0", **kw)
    rel = gym.make("diffsim_env:DiffDriveWheels-v0", baseline_reward=True, **kw)
    m = Simulator("random_tracks_tuned", seed=21, log=False).run()
    rets = []
    for env in (plain, rel):
        env.reset(seed=21)
        ret, a = 0.0, np.array([0.4, -0.3], np.float32)
        while True:
            _, r, term, trunc, _ = env.step(a)
            ret += r
            if term or trunc:
                break
        rets.append(ret)
    assert rets[1] - rets[0] == pytest.approx(m["tracking_cost"] * m["ticks"], rel=1e-9)
    with pytest.raises(TypeError, match="baseline_reward"):
        gym.make("diffsim_env:DiffDriveWheels-v0", baseline_reward=1)

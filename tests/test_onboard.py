"""diffsim_env.Onboard: the onboard stack fed a simulation's (or an environment's) own
readings gives its commands bit for bit; bad input never reaches a motor."""

from __future__ import annotations

import numpy as np
import pytest

import diffsim_env
from diffsim_env import Onboard, Simulator, identify, load_problem
from diffsim_env.evaluate import load_policy, load_run, replay
from diffsim_env.identify import EXPERIMENT_COLUMNS
from diffsim_env.onboard import OnboardError


def readings(log: dict[str, np.ndarray], k: int) -> tuple[tuple[float, float], tuple[float, ...]]:
    return (log["ur_hat"][k], log["ul_hat"][k]), (
        log["meas_x"][k],
        log["meas_y"][k],
        log["meas_theta"][k],
    )


def drive(task, seed: int, residual: bool | None) -> tuple[dict, np.ndarray]:
    """A simulation's log and the commands an Onboard gives on its readings (``residual``:
    None for the law alone, else offsets added or wheel commands given instead)."""
    sim = Simulator(task, seed=seed)
    rng = np.random.default_rng(seed)
    extra = rng.normal(scale=4.0, size=(sim.n_ticks, 2))
    for k in range(sim.n_ticks):
        sim.tick(None if residual is None else tuple(extra[k]), residual=bool(residual))
    log = sim.log()
    board = Onboard(task)
    out = []
    for k in range(len(log["k"])):
        enc, meas = readings(log, k)
        cmd = None if residual is None else tuple(extra[k])
        out.append(board.step(enc, meas, cmd, residual=bool(residual)))
    return log, np.array(out), board


@pytest.mark.parametrize(
    "name", ["feasible", "dead_reckoning", "obstacles", "random_tracks_mpc", "random_tracks_tuned"]
)
@pytest.mark.parametrize("residual", [None, True, False])
def test_fed_a_simulators_readings_it_gives_its_commands_bit_for_bit(name, residual):
    p = load_problem(name)
    task = p.episode(4) if p.randomized else p
    log, out, board = drive(task, 4, residual)
    assert np.array_equal(out[:, 0], log["ur_cmd"]) and np.array_equal(out[:, 1], log["ul_cmd"])
    own = board.log()
    for c in ("t", "est_x", "est_theta", "hat_post_y", "ref_x", "ir", "il", "detS", "P11"):
        assert np.array_equal(own[c], log[c], equal_nan=True), c
    assert board.done and board.k == task.n_ticks


def test_every_shipped_policy_commands_as_in_its_environment():
    for name in diffsim_env.bundled_models():
        path, cfg = load_run(name)
        log, task, _ = replay(load_policy(path, cfg), seed=21)
        board = Onboard(task, policy=name)
        out = np.array([board.step(*readings(log, k)) for k in range(len(log["k"]))])
        assert np.array_equal(out[:, 0], log["ur_cmd"]), name
        assert np.array_equal(out[:, 1], log["ul_cmd"]), name
        # reset() starts over: the same commands again.
        board.reset()
        again = [board.step(*readings(log, k)) for k in range(5)]
        assert np.array_equal(np.array(again), out[:5]), name


def test_a_policy_that_does_not_fit_is_refused_naming_both():
    task = load_problem("random_tracks").episode(1)  # the geometric law
    with pytest.raises(OnboardError, match=r"controller.type is geometric.*ppo_residual_mpc.*mpc"):
        Onboard(task, policy="ppo_residual_mpc")
    with pytest.raises(OnboardError, match="policy: no such model file"):
        Onboard(task, policy="no/such/model")
    with pytest.raises(TypeError, match="policy: expected a model's path"):
        Onboard(task, policy=3)
    board = Onboard(task, policy="ppo_residual")
    with pytest.raises(ValueError, match="wheel_cmd: a policy commands"):
        board.step((0.0, 0.0), (0.0, 0.0, 0.0), wheel_cmd=(1.0, 1.0))
    with pytest.raises(ValueError, match="wheel_cmd: a policy commands"):
        board.step((0.0, 0.0), (0.0, 0.0, 0.0), residual=True)
    with pytest.raises(ValueError, match="gains: a policy drives this Onboard"):
        board.set_gains([1.0] * 7)
    assert board.k == 0


def test_a_failing_policy_leaves_no_half_tick():
    task = load_problem("random_tracks").episode(1)
    board = Onboard(task, policy="ppo_residual")

    def broken(obs):
        raise RuntimeError("the network is gone")

    board.policy.act = broken
    with pytest.raises(RuntimeError, match="the network is gone"):
        board.step((0.0, 0.0), (0.0, 0.0, 0.0))
    with pytest.raises(RuntimeError, match="the policy failed at tick 0; nothing was commanded"):
        board.step((0.0, 0.0), (0.0, 0.0, 0.0))
    board.reset()
    board.policy = Onboard(task, policy="ppo_residual").policy
    assert board.k == 0 and len(board.step((0.0, 0.0), (0.0, 0.0, 0.0))) == 2


def test_a_randomized_problem_is_refused_unless_a_task_is_drawn():
    with pytest.raises(OnboardError, match="problem: it has a randomize: section"):
        Onboard("random_tracks")
    assert Onboard(load_problem("random_tracks").episode(0)).n_ticks > 0


def test_bad_readings_never_reach_a_motor():
    board = Onboard("feasible")
    for kwargs, err, match in [
        ({"encoders": (float("nan"), 0.0)}, ValueError, "encoders: must be finite, got NaN"),
        ({"encoders": (0.0, 0.0, 0.0)}, ValueError, "encoders: expected 2 numbers"),
        ({"encoders": "ab"}, TypeError, "encoders: expected 2 numbers"),
        ({"encoders": (True, 0.0)}, TypeError, "encoders: expected real numbers"),
        ({"encoders": None}, TypeError, "encoders: expected 2 numbers"),
        ({"encoders": b"ab"}, TypeError, "encoders: expected 2 numbers .* got bytes"),
        ({"encoders": ("a", 0.0)}, TypeError, r"encoders\[0\]: expected a real number, got 'a'"),
        ({"encoders": np.array([0.0, np.nan])}, ValueError, "encoders: must be finite"),
        ({"encoders": (0, 0), "residual": True}, ValueError, "residual: True needs a wheel_cmd"),
        ({"encoders": (0, 0), "residual": "yes"}, TypeError, "residual: expected True or False"),
        (
            {"encoders": (0, 0), "measurement": (0.0, float("inf"), 0.0)},
            ValueError,
            "measurement: must be finite",
        ),
        ({"encoders": (0, 0), "measurement": (0.0, 0.0)}, ValueError, "measurement: expected 3"),
        ({"encoders": (0, 0), "wheel_cmd": (0.0, float("nan"))}, ValueError, "wheel_cmd: must be"),
    ]:
        with pytest.raises(err, match=match):
            board.step(**kwargs)
        assert board.k == 0, kwargs  # nothing was stepped
    ur, ul = board.step(np.array([1.0, 2.0]), None)  # an array is a sequence too
    assert (ur, ul) == (board.log()["ur_cmd"][0], board.log()["ul_cmd"][0])
    while not board.done:
        board.step((0.0, 0.0))
    with pytest.raises(RuntimeError, match="the run is done"):
        board.step((0.0, 0.0))


def test_without_a_measurement_the_filter_predicts_only():
    board = Onboard("feasible")
    p0 = board.covariance.copy()
    board.step((10.0, 10.0), None)
    assert board.covariance[0, 0] > p0[0, 0]
    log = board.log()
    assert np.isnan(log["meas_x"][0]) and log["has_meas"][0] == 0.0
    assert np.isnan(log["detS"][0])


def test_its_log_is_one_identification_reads(tmp_path):
    log, _, board = drive(load_problem("peer_default"), 2, None)
    own = board.log()
    for c in EXPERIMENT_COLUMNS:
        assert c in own
    a = identify("peer_default", [log])
    b = identify("peer_default", [own])
    assert a["estimates"] == b["estimates"]


def test_set_knobs_acts_as_the_problem_with_those_knobs():
    for name, values in (
        ("feasible", [4.0, 6.0, 2.0, 0.3, 0.3, 0.1, 0.1]),
        ("random_tracks_mpc", [2.0, 0.5, 0.01, 0.01]),
    ):
        p = load_problem(name)
        task = p.episode(2) if p.randomized else p
        log, _, _ = drive(task.with_knobs(values), 2, None)
        board = Onboard(task)
        board.set_knobs(values)
        assert board.knobs["values"] == pytest.approx(values)
        out = np.array([board.step(*readings(log, k)) for k in range(len(log["k"]))])
        assert np.array_equal(out[:, 0], log["ur_cmd"]), name
    with pytest.raises(ValueError, match=r"knobs: needs 7 values"):
        Onboard("feasible").set_knobs([1.0, 2.0])


@pytest.mark.parametrize("residual", [None, True, False])
def test_a_cascaded_mpc_variant_onboard_gives_its_commands_bit_for_bit(residual):
    d = load_problem("random_tracks_mpc").to_dict()
    d["controller"]["mpc"].update(inner="pi", resolve_every=2, along=3.0)
    task = load_problem(d).episode(6)
    log, out, board = drive(task, 6, residual)
    assert np.array_equal(out[:, 0], log["ur_cmd"]) and np.array_equal(out[:, 1], log["ul_cmd"])
    assert np.array_equal(board.log()["ir"], log["ir"])
    # Its knobs include the wheel loops' gains: set onboard, as the problem with them.
    values = [*task.knobs["values"][:5], 0.3, 0.2, 0.01, 0.02]
    log, _, _ = drive(task.with_knobs(values), 6, None)
    board = Onboard(task)
    board.set_knobs(values)
    assert board.knobs["values"] == pytest.approx(values)
    out = np.array([board.step(*readings(log, k)) for k in range(len(log["k"]))])
    assert np.array_equal(out[:, 0], log["ur_cmd"])

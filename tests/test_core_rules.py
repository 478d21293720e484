"""The rules Python draws but does not define: the law's knobs, the cost's pairing and the
estimation error in the log, the reference's wheel speeds, angle wrapping and the parameter
registry all come from the core."""

import numpy as np
import pytest

import diffsim_env
from diffsim_env import _core


def test_the_law_states_its_knobs_and_takes_new_values():
    geo = diffsim_env.load_problem("empty")
    k = geo.knobs
    assert (k["key"], k["field"]) == ("gains", "controller.gains")
    assert k["names"] == list(_core.gain_names()) and k["values"] == list(geo.gains)
    assert geo.differentiable
    assert geo.with_knobs([1, 2, 3, 0.1, 0.2, 0.3, 0.4]).gains == [1, 2, 3, 0.1, 0.2, 0.3, 0.4]
    mpc = diffsim_env.load_problem("random_tracks_mpc")
    k = mpc.knobs
    assert k["key"] == "mpc_weights" and k["names"] == list(_core.mpc_weight_names())
    assert not mpc.differentiable
    assert mpc.with_knobs([2, 1, 0.1, 0.01]).knobs["values"] == [2, 1, 0.1, 0.01]
    with pytest.raises(ValueError, match=r"^weights: needs 4 values"):
        mpc.with_knobs([1, 2], "weights")
    with pytest.raises(ValueError, match=r"weights\.effort"):
        mpc.with_knobs([1, 1, -1, 0], "weights")


def test_the_log_pairs_the_tracking_error_as_the_cost_does():
    sim = diffsim_env.Simulator("obstacles", seed=3)
    sim.run()
    log = sim.log()
    n = len(log["t"])
    nxt = np.minimum(np.arange(n) + 1, n - 1)
    dx, dy = log["x"] - log["ref_x"][nxt], log["y"] - log["ref_y"][nxt]
    assert np.allclose(log["err_pos"], np.hypot(dx, dy), rtol=1e-12, atol=1e-15)
    dth = log["theta"] - log["ref_theta"][nxt]
    assert np.allclose(np.cos(log["err_heading"]), np.cos(dth), atol=1e-12)
    assert np.all(np.abs(log["err_heading"]) <= np.pi)
    cost = log["err_pos"] ** 2 + log["err_heading"] ** 2
    assert np.allclose(cost, log["cost"], rtol=1e-9, atol=1e-15)


def test_the_log_carries_the_estimation_error_against_the_pose_it_refers_to():
    p = diffsim_env.load_problem("obstacles")
    sim = diffsim_env.Simulator(p, seed=4)
    sim.run()
    log = sim.log()
    start = p.to_dict()["start"]
    before_x = np.concatenate([[start[0]], log["x"][:-1]])
    assert np.allclose(log["est_err_x"], log["est_x"] - before_x, atol=1e-15)
    assert np.all(np.abs(log["est_err_theta"]) <= np.pi)
    assert np.abs(log["est_err_x"]).max() > 0  # a noisy estimate


def test_the_reference_states_the_wheel_speeds_it_needs_of_the_true_robot():
    p = diffsim_env.load_problem("empty")
    ref, robot = p.reference(), p.to_dict()["robot"]
    r, b = robot["wheel_radius"], robot["base_diameter"]
    assert np.allclose(ref["ur"], (ref["v"] + 0.5 * b * ref["omega"]) / r, rtol=1e-12)
    assert np.allclose(ref["ul"], (ref["v"] - 0.5 * b * ref["omega"]) / r, rtol=1e-12)
    f = p.feasibility()
    assert f["ref_wheel_speed"] == pytest.approx(np.abs([ref["ur"], ref["ul"]]).max(), rel=1e-12)


def test_the_peak_wheel_speed_is_either_wheels():
    # A right turn: the left wheel, outside the turn, needs the higher speed.
    d = diffsim_env.load_problem("empty").to_dict()
    d["goal"], d["planner"] = [1.0, -1.0, -1.57], {"waypoints": [], "time": 4.0}
    p = diffsim_env.load_problem(d)
    ref, f = p.reference(), p.feasibility()
    right, left = np.abs(ref["ur"]).max(), np.abs(ref["ul"]).max()
    assert left > 1.03 * right
    assert f["ref_wheel_speed"] == pytest.approx(left, rel=1e-12)


def test_angles_are_wrapped_by_the_core():
    a = np.array([np.pi, -np.pi, 3 * np.pi, 1e-300 - np.pi, 0.5, np.nan])
    w = _core.wrap_angle(a)
    assert np.all((w[:-1] >= -np.pi) & (w[:-1] < np.pi)) and np.isnan(w[-1])
    assert w[4] == 0.5
    assert _core.wrap_angle(np.zeros((2, 3))).shape == (2, 3)


def test_one_registry_names_every_identifiable_and_differentiable_field():
    reg = {f["name"]: f for f in _core.parameter_registry()}
    assert set(_core.sensitivity_parameters()) <= set(reg)
    for name, rng in _core.identify_parameter_ranges():
        assert tuple(reg[name]["range"]) == tuple(rng)
    assert reg["robot.slip"]["fields"] == ["slip_r", "slip_l"]
    assert reg["sensors.noise_pos"]["moves"] == ["estimator.noise_pos"]
    for f in reg.values():
        assert set(f["moves"]) <= set(_core.sensitivity_parameters())


def test_simulate_says_when_mpc_fell_back_and_writes_strict_json(tmp_path):
    import json
    import subprocess
    import sys

    import yaml

    # The seed's default problem under MPC with a starved solver: the wheel bounds are active,
    # so one iteration does not converge.
    d = diffsim_env.load_problem("empty").to_dict()
    d["controller"].update(type="mpc", mpc={"max_iterations": 1, "tolerance": 1e-12})
    path = tmp_path / "starved.yaml"
    path.write_text(yaml.safe_dump(d))

    def simulate(*args: str) -> subprocess.CompletedProcess:
        cmd = [sys.executable, "-m", "diffsim_env", "simulate", "--problem", str(path), *args]
        r = subprocess.run([*cmd, "--out-dir", str(tmp_path)], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        return r

    simulate("--output", "s", "--quiet")
    summary = json.loads((tmp_path / "results" / "s.json").read_text(), parse_constant=float)
    n = summary["metrics"]["mpc_fallbacks"]
    assert n > 0
    r = simulate("--output", "t")
    assert f", {n} MPC fallbacks (ticks on the geometric law)" in r.stdout.splitlines()[0]

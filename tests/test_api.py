"""The Python API: load_problem, Problem, Simulator."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from conftest import DATA, DEFAULT_RUNS, read_golden

import diffsim_env
from diffsim_env import Problem, Simulator, load_problem


def test_load_problem_from_name_path_dict_and_problem():
    by_name = load_problem("empty")
    by_path = load_problem(diffsim_env.problem_path("empty"))
    by_str_path = load_problem(str(DATA / "seed_noisy.yaml"))
    by_dict = load_problem(by_name.to_dict())
    assert by_name == by_path == by_str_path == by_dict
    assert load_problem(by_name) is by_name
    assert isinstance(by_name, Problem)
    assert by_name.n_ticks == 501 and by_name.dt == 0.01
    assert by_name.gains == [5.0, 5.0, 3.0, 0.4, 0.4, 0.2, 0.2]
    assert "empty" in diffsim_env.bundled_problems()
    # YAML round trip.
    assert Problem.from_yaml(by_name.to_yaml()) == by_name


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (
            lambda d: d["robot"].update(time_constant=-0.1),
            "robot.time_constant: must be >= 0, got -0.1",
        ),
        (lambda d: d.pop("sim_time"), "sim_time: missing field"),
        (lambda d: d.update(time_step=float("nan")), "time_step: must be a finite number"),
        (lambda d: d["robot"].update(wheel_radiuss=1.0), "robot.wheel_radiuss: unknown key"),
        (lambda d: d.update(goal=[1.0]), "goal: expected 2 or 3 numbers"),
        (lambda d: d["planner"].update(waypoints=5), "planner.waypoints: "),
        (lambda d: d["estimator"].update(type="ukf"), "estimator.type: unknown variant"),
        (lambda d: d["controller"].update(gains=[1, 2, 3]), "controller.gains: expected 7 gains"),
        (lambda d: d["robot"].update(slip_l=1.5), "robot.slip_l: must be in [0, 1)"),
        (lambda d: d["robot"].update(wheel_radius="big"), "robot.wheel_radius: "),
    ],
)
def test_bad_problem_dicts_raise_value_error_naming_the_field(edit, field):
    d = load_problem("empty").to_dict()
    edit(d)
    with pytest.raises(ValueError) as e:
        load_problem(d)
    assert str(e.value).startswith(field), str(e.value)


def test_bad_problem_sources(tmp_path: Path):
    with pytest.raises(ValueError, match="no bundled problem 'nope'"):
        load_problem("nope")
    with pytest.raises(ValueError, match="no such file"):
        load_problem(str(tmp_path / "missing.yaml"))
    bad = tmp_path / "bad.yaml"
    bad.write_text("sim_time: [1, 2\n")
    with pytest.raises(ValueError, match=r"^\(document\)|sim_time"):
        load_problem(bad)
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    with pytest.raises(ValueError, match="empty"):
        load_problem(empty)
    with pytest.raises(TypeError, match="problem"):
        load_problem(3.5)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="expected a dict"):
        Problem.from_dict([1, 2])  # type: ignore[arg-type]


@pytest.mark.parametrize("case", ["empty_ideal", "lag_saturation", "dead_reckoning"])
def test_golden_cases_through_simulator(case: str):
    golden = read_golden(f"{case}.csv")
    sim = Simulator(DATA / f"{case}.yaml", seed=0)
    metrics = sim.run()
    log = sim.log()
    assert metrics["ticks"] == len(golden["k"]) == len(log["k"])
    compared = 0
    for name, want in golden.items():
        if name == "t_grid":
            continue
        got = log[name]
        nan = np.isnan(want)
        assert np.array_equal(nan, np.isnan(got)), name
        assert np.max(np.abs(got[~nan] - want[~nan]), initial=0.0) <= 1e-6, name
        compared += 1
    assert compared == len(golden) - 1


def test_simulator_tick_by_tick():
    sim = Simulator("feasible", seed=3)
    assert (sim.k, sim.t, sim.done) == (0, 0.0, False)
    ref0 = sim.reference
    rec = sim.tick()
    assert set(rec) == set(diffsim_env.signals())
    assert rec["k"] == 0 and rec["ref_x"] == ref0["x"]
    assert sim.k == 1 and math.isclose(sim.t, 0.01)
    assert (rec["x"], rec["y"], rec["theta"]) == sim.pose
    assert (rec["est_x"], rec["est_y"], rec["est_theta"]) == sim.estimate
    # Wheel commands replace the controller (clipped to max_wheel_speed).
    rec = sim.tick((1000.0, -1000.0))
    assert (rec["ur_cmd"], rec["ul_cmd"]) == (150.0, -150.0)
    rec = sim.tick((0.0, 0.0), residual=True)
    assert rec["k"] == 2
    while not sim.done:
        sim.tick()
    with pytest.raises(RuntimeError, match="done"):
        sim.tick()
    m = sim.metrics()
    assert m["ticks"] == sim.n_ticks == 501
    log = sim.log()
    assert all(len(v) == 501 for v in log.values())
    assert log["ur_cmd"][1] == 150.0


@pytest.mark.parametrize(
    ("cmd", "error"),
    [
        ((float("nan"), 0.0), ValueError),
        ((1.0,), ValueError),
        ((1.0, 2.0, 3.0), ValueError),
        ("ab", TypeError),
        (3.0, TypeError),
        ((float("inf"), 1.0), ValueError),
    ],
)
def test_bad_wheel_commands(cmd, error):
    sim = Simulator("ideal", seed=0)
    with pytest.raises(error, match="wheel_cmd"):
        sim.tick(cmd)
    assert sim.k == 0


def test_same_seed_same_episode_bit_for_bit():
    a = Simulator("empty", seed=11)
    b = Simulator("empty", seed=11)
    a.run()
    b.run()
    la, lb = a.log(), b.log()
    for name in la:
        assert np.array_equal(la[name], lb[name], equal_nan=True), name
    c = Simulator("empty", seed=12)
    c.run()
    assert not np.array_equal(la["x"], c.log()["x"])
    a.reset(11)
    assert a.k == 0 and a.seed == 11
    assert a.run() == b.metrics()


def test_set_gains():
    sim = Simulator("feasible", seed=1)
    base = sim.run()
    sim.reset(1)
    sim.set_gains([2.0, 2.0, 2.0, 0.2, 0.2, 0.1, 0.1])
    assert sim.gains == [2.0, 2.0, 2.0, 0.2, 0.2, 0.1, 0.1]
    assert sim.run() != base
    with pytest.raises(ValueError, match=r"gains\.kx: must be >= 0"):
        sim.set_gains([-1.0, 2, 2, 0.2, 0.2, 0.1, 0.1])
    with pytest.raises(ValueError, match="gains: expected 7 gains"):
        sim.set_gains([1.0, 2.0])
    with pytest.raises(ValueError, match=r"gains\.ky: must be a finite number"):
        sim.set_gains([1.0, float("nan"), 2, 0.2, 0.2, 0.1, 0.1])


@pytest.mark.parametrize("seed", [-1, 2**64, 1.5, "x", True])
def test_bad_seeds(seed):
    with pytest.raises(ValueError, match="seed"):
        Simulator("ideal", seed=seed)


def test_final_error_and_collided_match_their_definitions():
    # The tracking costs are pinned in test_cost.py.
    sim = Simulator("feasible", seed=2)
    m = sim.run()
    log = sim.log()
    goal = load_problem("feasible").to_dict()["goal"]
    fe = math.hypot(log["x"][-1] - goal[0], log["y"][-1] - goal[1])
    assert math.isclose(m["final_error"], fe, rel_tol=1e-12)
    assert m["collided"] is False and not log["collided"].any()


def test_reference_arrays():
    p = load_problem("ideal")
    r = p.reference()
    golden = read_golden("empty_ideal_reference.csv")
    for name in ("x", "y", "theta", "vx", "vy", "omega", "ax", "ay"):
        assert np.max(np.abs(r[name] - golden[name])) < 1e-6, name
    assert np.allclose(r["v"], np.hypot(r["vx"], r["vy"]))
    assert np.allclose(r["omega"], r["kappa"] * r["v"])


def test_bundled_models_are_in_the_package():
    models = diffsim_env.bundled_models()
    assert models == DEFAULT_RUNS
    for name in models:
        path = diffsim_env.model_path(name)
        assert path.name == "model.zip" and (path.parent / "config.yaml").is_file()
    with pytest.raises(ValueError, match="no bundled model 'nope'"):
        diffsim_env.model_path("nope")
    # `diffsim evaluate --model NAME` finds a bundled model by its name.
    from diffsim_env.evaluate import load_run

    path, cfg = load_run("ppo_gains")
    assert path == diffsim_env.model_path("ppo_gains") and cfg["env_id"] == "DiffDriveGains-v0"

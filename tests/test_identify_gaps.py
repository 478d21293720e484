"""Identification from logs whose pose sensor runs slower than the control loop or drops
frames: a tick without a measurement has NaN ``meas_*`` and is predicted only. Partly missing
rows and logs without measurements are refused, naming the log, row and column."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import one_line_error

import diffsim_env as de
from diffsim_env.active import PlantError, SimulatedPlant, active_tune
from diffsim_env.cli import main
from diffsim_env.identify import LogError, experiment_array, identify, read_log
from diffsim_env.plants import example

DATA = Path(__file__).parent / "data"
MODEL = DATA / "active_model.yaml"
PLANT = DATA / "active_plant.yaml"
MEAS = ("meas_x", "meas_y", "meas_theta")


def thinned(log: dict[str, np.ndarray], keep) -> dict[str, np.ndarray]:
    """``log`` with the pose measurement of the ticks where ``keep`` is false NaN, and
    Onboard's ``has_meas`` column."""
    out = dict(log)
    keep = np.asarray(keep, dtype=bool)
    for c in MEAS:
        out[c] = np.where(keep, log[c], np.nan)
    out["has_meas"] = keep.astype(float)
    return out


def write(path: Path, log: dict[str, np.ndarray]) -> Path:
    np.savetxt(
        path,
        np.column_stack(list(log.values())),
        delimiter=",",
        header=",".join(log),
        comments="",
        fmt="%.17g",
    )
    return path


@pytest.fixture(scope="module")
def sim_log() -> dict[str, np.ndarray]:
    sim = de.Simulator("peer_default", seed=21)
    sim.run()
    return sim.log()


def test_the_cli_identifies_a_log_with_a_pose_every_fifth_tick(sim_log, tmp_path, capsys):
    n = len(sim_log["t"])
    keep = np.arange(n) % 5 == 0
    path = write(tmp_path / "gaps.csv", thinned(sim_log, keep))
    out = tmp_path / "out"
    assert main(["identify", str(path), "--problem", "peer_default", "--output", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert (out / "identify.pdf").stat().st_size > 0
    robot = de.load_problem("peer_default").to_dict()["robot"]
    est = s["estimates"]
    assert abs(est["robot.wheel_radius"]["value"] / robot["wheel_radius"] - 1) < 0.01, est
    assert abs(est["robot.base_diameter"]["value"] / robot["base_diameter"] - 1) < 0.05, est
    # The same log measured on every tick knows the geometry better.
    full = identify("peer_default", [sim_log])
    for name in ("robot.wheel_radius", "robot.base_diameter"):
        assert full["estimates"][name]["std"] < est[name]["std"], name
    # Innovations on the measured ticks after the first only.
    res = identify("peer_default", [thinned(sim_log, keep)])
    inn = res["traces"][0]["innovation"]
    assert inn.shape == (n, 3)
    np.testing.assert_array_equal(np.isfinite(inn[:, 0]), keep & (np.arange(n) > 0))
    assert np.isfinite(res["traces"][0]["predicted"][1:]).all()
    assert res["estimates"] == s["estimates"]


def test_the_example_plant_at_a_slow_pose_rate_and_with_latency_is_identified(tmp_path):
    # The plant's own log: Onboard in the loop, NaN meas_* between the pose sensor's samples.
    robot = de.load_problem(MODEL).to_dict()["robot"]
    r = example.drive(MODEL, tmp_path / "rate.csv", seed=3, pose_rate_hz=20)
    assert np.isfinite(read_log(r.log)["meas_x"]).sum() == 101
    res = identify(MODEL, [r.log])
    est = res["estimates"]
    assert res["converged"] and not res["warnings"], res["warnings"]
    assert abs(est["robot.wheel_radius"]["value"] / robot["wheel_radius"] - 1) < 0.02, est
    assert abs(est["robot.base_diameter"]["value"] / robot["base_diameter"] - 1) < 0.05, est
    # With latency the ticks before the first sample arrives have none: the filter starts at
    # the first measured tick (the latency itself is not in the model: no accuracy asked).
    r = example.drive(MODEL, tmp_path / "latency.csv", seed=3, pose_latency_ms=30)
    measured = np.isfinite(read_log(r.log)["meas_x"])
    assert not measured[:3].any() and measured[3:].all()
    res = identify(MODEL, [r.log])
    assert res["converged"]
    assert np.isnan(res["traces"][0]["predicted"][:4]).all()
    assert np.isfinite(res["traces"][0]["predicted"][4:]).all()


def test_logs_without_measurements_or_with_partly_missing_rows_are_refused(
    sim_log, tmp_path, capsys
):
    n = len(sim_log["t"])

    def refused(name, log, *needles):
        path = write(tmp_path / name, log)
        out = tmp_path / f"out_{name}"
        one_line_error(
            capsys,
            ["identify", str(path), "--problem", "peer_default", "--output", str(out)],
            str(path),
            *needles,
        )
        with pytest.raises(LogError, match=re.escape(f"{name}: ")):
            experiment_array(log, 0.01, name)
        assert not out.exists() or not any(out.iterdir())

    refused("none.csv", thinned(sim_log, np.zeros(n)), "none of its", "at least 3")
    ends = np.isin(np.arange(n), [0, n - 1])
    refused("two.csv", thinned(sim_log, ends), "only 2 of its")
    part = thinned(sim_log, np.arange(n) % 2 == 0)
    part["meas_theta"][7] = 0.3  # meas_x, meas_y NaN on row 8, meas_theta not
    refused("part.csv", part, "row 8 has a non-finite meas_x", "all three")
    enc = thinned(sim_log, np.arange(n) % 2 == 0)
    enc["ul_hat"] = enc["ul_hat"].copy()
    enc["ul_hat"][9] = np.nan  # an encoder reading on a tick without a pose
    refused("enc.csv", enc, "row 10 has a non-finite ul_hat")
    inf = dict(sim_log)
    inf["meas_y"] = np.where(np.arange(n) == 4, np.inf, sim_log["meas_y"])
    refused("inf.csv", inf, "row 5 has a non-finite meas_y (inf)")


def test_the_active_loop_takes_a_plant_log_with_gaps_and_refuses_one_without_poses(tmp_path):
    hidden = SimulatedPlant(PLANT)

    def plant(every):
        def drive(experiment: Path) -> Path:
            log = tmp_path / f"log_{every}.csv"
            hidden(experiment, log, 1)
            full = read_log(log)
            k = np.arange(len(full["t"]))
            write(log, thinned(full, k % every == 0 if every else np.zeros(len(k))))
            return log

        return drive

    small = dict(candidates=3, realizations=4, trials=4, posterior_draws=3, predict_seeds=2)
    s = active_tune(plant(4), MODEL, budget=1, output=tmp_path / "a", pdf=False, **small)
    truth = de.load_problem(PLANT).to_dict()["robot"]
    est = s["rounds"][1]["estimates"]["robot.wheel_radius"]["value"]
    assert abs(est / truth["wheel_radius"] - 1) < 0.03, est
    with pytest.raises(PlantError, match=r"round 1: the plant's log .* none of its"):
        active_tune(plant(0), MODEL, budget=1, output=tmp_path / "b", pdf=False, **small)

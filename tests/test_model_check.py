"""The model check of an identification: a robot of the model's own structure passes, robots
of another structure (the stand-in's, written apart from diffsim's model) fail with what they
suggest, and the active loop does not deploy a model that fails it."""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import diffsim_env
from diffsim_env.identify import DEFAULT_PARAMETERS, identify
from diffsim_env.plants.example import drive

PROBLEM = "peer_default"
DATA = Path(__file__).parent / "data"
TEST_FIELDS = {"what", "statistic", "threshold", "pass"}
IDENTIFY = (sys.executable, "-m", "diffsim_env", "identify")
ACTIVE = (sys.executable, "-m", "diffsim_env", "active", "--plant")


def standin_log(path: Path, seed: int = 0, **settings) -> Path:
    with contextlib.redirect_stdout(io.StringIO()):
        drive(PROBLEM, path, seed=seed, **settings)
    return path


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("check")
    return {
        "own": standin_log(d / "own.csv"),
        "delay": standin_log(d / "delay.csv", delay_ms=40),
        "motor": standin_log(d / "motor.csv", motor=(1.6, 0.4)),
    }


def test_a_robot_of_the_models_structure_passes_every_test(logs):
    mc = identify(PROBLEM, [logs["own"]])["model_check"]
    assert mc["model_fits"] is True and mc["warning"] is None
    assert mc["replicates"] == 200 and mc["level"] == 0.02
    assert {
        "pose_frozen",
        "encoder_range",
        "encoder_gain",
        "turn_direction",
        "command_correlation",
        "encoder_whiteness",
        "pose_whiteness",
        "heading_bias",
        "position_bias",
        "innovation_speed",
        "innovation_size",
        "encoder_size",
        "robust_vs_fisher",
    } <= set(mc["tests"])
    for name, t in mc["tests"].items():
        assert set(t) >= TEST_FIELDS, name
        assert t["pass"] and t["statistic"] <= t["threshold"], name
        assert t.get("lower", -np.inf) <= t["statistic"], name
        assert "suggestion" not in t


def test_a_delay_the_model_lacks_fails_and_is_named_then_identified(logs):
    res = identify(PROBLEM, [logs["delay"]])
    mc = res["model_check"]
    assert mc["model_fits"] is False
    assert not mc["tests"]["command_correlation"]["pass"]
    # One warning line, naming what fails and what it suggests.
    line = [w for w in res["warnings"] if w.startswith("model check:")]
    assert line == [mc["warning"]]
    assert "command_correlation" in line[0]
    assert "actuation delay of about 40 ms" in line[0] and "robot.delay_ticks" in line[0]
    # With the delay in the model, the check clears and the delay is found to the tick.
    res = identify(PROBLEM, [logs["delay"]], [*DEFAULT_PARAMETERS, "robot.delay_ticks"])
    assert res["delay_ticks"] == 4
    assert res["model_check"]["model_fits"] is True


def test_a_ringing_motor_fails_the_check(logs):
    mc = identify(PROBLEM, [logs["motor"]])["model_check"]
    assert mc["model_fits"] is False
    assert not mc["tests"]["encoder_whiteness"]["pass"]


def test_false_alarms_on_the_models_own_structure_are_rare(tmp_path):
    # Ten fixed seeds (deterministic): at the benchmark's rate (at most 5 %: bench_check.py),
    # 3 or more would have a probability of about 1 %.
    fails = [
        not identify(PROBLEM, [standin_log(tmp_path / f"{s}.csv", seed=s)])["model_check"][
            "model_fits"
        ]
        for s in range(1, 11)
    ]
    assert sum(fails) <= 2, fails


def test_held_out_logs_are_scored_by_k_step_prediction(logs, tmp_path):
    other = standin_log(tmp_path / "other.csv", seed=5)
    mc = identify(PROBLEM, [logs["own"]], validate=[other])["model_check"]
    assert mc["tests"]["validation"]["pass"] and mc["kstep"] == 20
    # A held-out log of another robot does not carry over.
    mc = identify(PROBLEM, [logs["own"]], validate=[logs["motor"]])["model_check"]
    assert not mc["tests"]["validation"]["pass"]


def test_noise_far_beyond_the_data_sheet_fails(logs, tmp_path):
    d = diffsim_env.load_problem(PROBLEM).to_dict()
    d["estimator"]["noise_pos"] /= 30.0  # a data sheet 30 times too optimistic
    sheet = tmp_path / "sheet.yaml"
    sheet.write_text(diffsim_env.load_problem(d).to_yaml())
    res = identify(sheet, [logs["own"]], [*DEFAULT_PARAMETERS, "sensors.noise_pos"])
    t = res["model_check"]["tests"]["position_noise_vs_datasheet"]
    assert not t["pass"] and t["statistic"] > 10
    assert "sensors.noise_pos is identified at" in t["suggestion"]


def test_the_experiments_argument_is_one_problem_per_log(logs):
    with pytest.raises(ValueError, match=r"^experiments: expected one problem per log \(1\)"):
        identify(PROBLEM, [logs["own"]], experiments=[PROBLEM, PROBLEM])
    mc = identify(PROBLEM, [logs["own"]], experiments=[PROBLEM])["model_check"]
    assert mc["model_fits"]


def test_the_cli_writes_the_check_to_the_summary_stderr_and_pdf(logs, tmp_path):
    out = tmp_path / "out"
    r = subprocess.run(
        [*IDENTIFY, str(logs["delay"]), "--problem", PROBLEM, "--output", str(out), "--quiet"],
        capture_output=True,
        text=True,
        check=True,
    )
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("warning: model check:")]
    assert len(lines) == 1 and "delay" in lines[0]
    s = json.loads((out / "summary.json").read_text())
    assert s["model_check"]["model_fits"] is False
    assert s["model_check"]["tests"]["command_correlation"]["pass"] is False
    # Four pages: the fit, the residuals, the model check, the estimates.
    assert (out / "identify.pdf").read_bytes().count(b"/Type /Page\n") + (
        out / "identify.pdf"
    ).read_bytes().count(b"/Type /Page ") >= 4


def _late_pose_plant(tmp_path: Path):
    def plant(experiment: Path) -> Path:
        log = tmp_path / f"{Path(experiment).stem}_robot.csv"
        with contextlib.redirect_stdout(io.StringIO()):
            drive(experiment, log, seed=3, pose_latency_ms=40)
        return log

    return plant


SMALL = dict(candidates=2, realizations=2, trials=2, posterior_draws=2, true_seeds=4)


def test_the_active_loop_does_not_deploy_a_model_that_fails_the_check(tmp_path):
    from diffsim_env.active import MismatchError, active_tune

    out = tmp_path / "out"
    plant = _late_pose_plant(tmp_path)  # a pose 40 ms late: no model of it
    with pytest.raises(
        MismatchError,
        match=r"^round 1: the identified model is not deployed: its model check: .*--allow-mismatch",
    ):
        active_tune(plant, "empty", budget=1, output=out, pdf=False, **SMALL)
    s = json.loads((out / "summary.json").read_text())
    assert [r["round"] for r in s["rounds"]] == [0]
    assert s["refused"]["round"] == 1 and s["refused"]["model_check"]["model_fits"] is False
    assert "round 0" in (out / "tuned.yaml").read_text().splitlines()[0]
    # Told to, it deploys, and says so in the round.
    s = active_tune(plant, "empty", budget=1, output=None, pdf=False, allow_mismatch=True, **SMALL)
    r1 = s["rounds"][1]
    assert r1["model_check"]["model_fits"] is False and r1["model_check"]["failed"]
    assert any(w.startswith("model check:") for w in r1["warnings"])


def test_the_active_loop_grows_the_model_where_the_robot_needs_it(tmp_path):
    from diffsim_env.active import SimulatedPlant, active_tune

    d = diffsim_env.load_problem("empty").to_dict()
    d["robot"]["motor_damping"] = 0.4  # a ringing motor: no first-order lag fits it
    plant = tmp_path / "ringing.yaml"
    plant.write_text(diffsim_env.load_problem(d).to_yaml())
    s = active_tune(SimulatedPlant(plant), "empty", budget=1, output=None, pdf=False, **SMALL)
    r1 = s["rounds"][1]
    assert r1["model_check"]["model_fits"] is True
    assert r1["estimates"]["robot.motor_damping"]["value"] == pytest.approx(0.4, rel=0.05)
    assert r1["warnings"][0].startswith("robot.motor_damping: identified (a second-order motor)")


def _mistaken_log(mistake: str, seed: int = 0) -> dict[str, np.ndarray]:
    """A stand-in run whose driver errs as drivers do: the log is what it recorded."""
    from diffsim_env.plants.standin import StandinRobot

    p = diffsim_env.load_problem(PROBLEM)
    hw = StandinRobot(p.to_dict(), seed=seed)
    board = diffsim_env.Onboard(p, log=False)
    rows, frozen = [], None
    while not board.done:
        (er, el), meas = hw.read()
        if mistake == "left encoder backwards":
            el = -el
        elif mistake == "encoders in deg/s":
            er, el = np.degrees(er), np.degrees(el)
        elif mistake == "left and right swapped":
            er, el = el, er
        elif mistake == "pose frozen" and board.k >= board.n_ticks // 2:
            frozen = frozen or meas
            meas = frozen
        ur, ul = board.step((er, el), meas)
        if mistake == "left and right swapped":
            hw.write(ul, ur)
        elif mistake == "right motor at 70 %":
            hw.write(0.7 * ur, ul)
        else:
            hw.write(ur, ul)
        rows.append((board.k * p.dt, ur, ul, er, el, *(meas or (np.nan,) * 3)))
    cols = ("t", "ur_cmd", "ul_cmd", "ur_hat", "ul_hat", "meas_x", "meas_y", "meas_theta")
    a = np.array(rows)
    return {c: a[:, i] for i, c in enumerate(cols)}


@pytest.mark.parametrize(
    "mistake, named",
    [
        ("pose frozen", "froze"),
        ("left encoder backwards", "left (ul_hat) encoder reads -1.00 times"),
        ("left and right swapped", "left and right swapped"),
        ("right motor at 70 %", "right (ur_hat) wheel turns 70 %"),
        ("encoders in deg/s", "encoders in other units"),
    ],
)
def test_a_drivers_mistake_fails_the_check_and_is_named(mistake, named):
    from diffsim_env.active import IDENTIFIED

    # Identified as the active loop does (the noise too, which would absorb the misfit).
    mc = identify(PROBLEM, [_mistaken_log(mistake)], list(IDENTIFIED))["model_check"]
    assert mc["model_fits"] is False
    assert named in mc["warning"], mc["warning"]

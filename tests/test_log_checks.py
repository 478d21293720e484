"""A log is checked against its experiment: given twice, returned again by the plant, partial,
or named ambiguously by a relative path, it is refused or named (never counted twice)."""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import diffsim_env
from diffsim_env.active import SimulatedPlant, active_tune
from diffsim_env.identify import LogError, identify, read_log
from diffsim_env.plant import CommandPlant, PlantError
from diffsim_env.plants.example import drive

PROBLEM = "peer_default"
IDENTIFY = (sys.executable, "-m", "diffsim_env", "identify")
SMALL = dict(candidates=2, realizations=2, trials=2, posterior_draws=2, true_seeds=4)


@pytest.fixture(scope="module")
def log(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("logs") / "a.csv"
    with contextlib.redirect_stdout(io.StringIO()):
        drive(PROBLEM, path, seed=0)
    return path


def test_a_log_given_twice_is_refused(log, tmp_path):
    with pytest.raises(LogError, match=r"^logs: .*a\.csv is the same log as .*a\.csv \(one"):
        identify(PROBLEM, [log, log])
    copy = tmp_path / "copy.csv"
    shutil.copyfile(log, copy)  # the same content under another name
    with pytest.raises(LogError, match=r"copy\.csv is the same log as .*a\.csv"):
        identify(PROBLEM, [log, copy])
    with pytest.raises(LogError, match=r"^validate: .*copy\.csv is the same log as"):
        identify(PROBLEM, [log], validate=[copy])
    r = subprocess.run(
        [*IDENTIFY, str(log), str(log), "--problem", PROBLEM, "--output", str(tmp_path / "out")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "is the same log as" in r.stderr
    assert not (tmp_path / "out").exists()


def test_a_partial_log_is_named(log, tmp_path):
    cols = read_log(log)
    part = tmp_path / "part.csv"
    names = list(cols)
    np.savetxt(
        part,
        np.column_stack([cols[c][:150] for c in names]),
        delimiter=",",
        header=",".join(names),
        comments="",
    )
    res = identify(PROBLEM, [part])
    assert any("150 rows, 30 % of the experiment's 501 ticks" in w for w in res["warnings"])
    assert not any("rows," in w for w in identify(PROBLEM, [log])["warnings"])


def test_the_active_loop_refuses_an_old_log_returned_again(tmp_path):
    hidden = SimulatedPlant("empty")
    first: list[Path] = []

    def plant(experiment: Path) -> Path:
        if first:  # round 2: the driver hands back round 1's log
            return first[0]
        out = tmp_path / "round1.csv"
        first.append(Path(hidden(experiment, out, 1)))
        return first[0]

    with pytest.raises(PlantError, match=r"^round 2: the plant's log .* is round 1's log again"):
        active_tune(plant, "empty", budget=2, output=tmp_path / "run", pdf=False, **SMALL)


def test_the_active_loop_refuses_a_partial_log(tmp_path):
    hidden = SimulatedPlant("empty")

    def plant(experiment: Path) -> Path:
        out = Path(hidden(experiment, tmp_path / "full.csv", 1))
        cols = read_log(out)
        names = list(cols)
        short = tmp_path / "short.csv"
        np.savetxt(
            short,
            np.column_stack([cols[c][: len(cols["t"]) // 3] for c in names]),
            delimiter=",",
            header=",".join(names),
            comments="",
        )
        return short

    with pytest.raises(PlantError, match=r"^round 1: the plant's log .* rows for an experiment of"):
        active_tune(plant, "empty", budget=1, output=None, pdf=False, **SMALL)


def test_the_active_loop_resamples_a_plant_log_at_another_rate_and_says_so(tmp_path):
    # A driver that logs at twice the control rate: between two ticks the command held, the
    # readings halfway. Resampled onto the problem's step, it is the log of the ticks.
    hidden = SimulatedPlant("empty")

    def plant(experiment: Path) -> Path:
        cols = read_log(Path(hidden(experiment, tmp_path / "ticks.csv", 1)))
        t = cols["t"]
        fine = np.arange(2 * len(t) - 1) * (t[1] - t[0]) / 2
        held = np.minimum(np.arange(len(fine)) // 2, len(t) - 1)
        out = {c: np.interp(fine, t, v) for c, v in cols.items()}
        out |= {c: cols[c][held] for c in ("ur_cmd", "ul_cmd")}
        out["t"] = fine
        path = tmp_path / "fast.csv"
        names = list(out)
        np.savetxt(
            path, np.column_stack([out[c] for c in names]), delimiter=",",
            header=",".join(names), comments="",
        )  # fmt: skip
        return path

    res = active_tune(plant, "empty", budget=1, output=None, pdf=False, **SMALL)
    said = [w for w in res["rounds"][1]["warnings"] if "resampled" in w]
    assert said, res["rounds"][1]["warnings"]
    assert res["rounds"][1]["model_check"]["model_fits"]


def test_a_relative_log_path_naming_two_files_is_refused(tmp_path, monkeypatch):
    exp_dir = tmp_path / "experiments"
    exp_dir.mkdir()
    experiment = exp_dir / "round_1.yaml"
    experiment.write_text(diffsim_env.load_problem("empty").to_yaml())
    # A stale log in the working directory and a fresh one beside the experiment.
    work = tmp_path / "work"
    work.mkdir()
    (work / "log.csv").write_text("stale\n")
    (exp_dir / "log.csv").write_text("fresh\n")
    monkeypatch.chdir(work)
    plant = CommandPlant(f"{sys.executable} -c \"print('log.csv')\"", timeout=60)
    with pytest.raises(PlantError, match=r"^round 1: the log path .* names two files: "):
        plant(experiment, exp_dir / "kept.csv", 1)
    os.remove(work / "log.csv")
    assert plant(experiment, exp_dir / "kept.csv", 1) == exp_dir / "log.csv"


def test_each_log_is_compared_with_its_own_experiment():
    # A shorter experiment than the belief's (as the active loop's designed tracks can be):
    # its full log is no partial log of the experiment it ran.
    d = diffsim_env.load_problem(PROBLEM).to_dict()
    d["sim_time"] = d["sim_time"] / 2
    short = diffsim_env.load_problem(d)
    sim = diffsim_env.Simulator(short, seed=0)
    sim.run()
    partial = [w for w in identify(PROBLEM, [sim.log()])["warnings"] if "partial log" in w]
    assert len(partial) == 1
    res = identify(PROBLEM, [sim.log()], experiments=[short])
    assert not [w for w in res["warnings"] if "partial log" in w]


def test_a_header_that_names_a_column_twice_is_refused(tmp_path):
    log = tmp_path / "twice.csv"
    log.write_text("t,ur_cmd,t\n0,1,2\n")
    with pytest.raises(LogError, match="header of distinct column names"):
        read_log(log)

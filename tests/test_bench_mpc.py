"""The small version of the benchmark of control at its best (scripts/bench_mpc.py): every stage
runs and writes what its results page reads."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("optuna")

ROOT = Path(__file__).resolve().parents[1]


def bench(*args: str, out: Path) -> subprocess.CompletedProcess:
    r = subprocess.run(
        [sys.executable, str(ROOT / "scripts/bench_mpc.py"), *args, "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stderr
    return r


def test_every_stage_of_the_benchmark_runs_on_a_small_budget(tmp_path):
    only = ("--only", "geometric", "mpc_terminal")
    bench("tune", "--trials", "3", "--realizations", "2", *only, out=tmp_path)
    runs = json.loads((tmp_path / "tune.json").read_text())["runs"]
    assert [r["name"] for r in runs] == ["geometric", "mpc_terminal"]
    # Equal terms: the same episodes for each, the filter's process noise among the knobs.
    assert {r["episodes"] for r in runs} == {6}
    assert all(r["names"][-2:] == ["proc_pos_std", "proc_theta_std"] for r in runs)
    r = bench("validate", "--episodes", "4", *only, out=tmp_path)
    v = json.loads((tmp_path / "validate.json").read_text())
    assert v["reference"] in ("geometric", "random_tracks_tuned (shipped)")
    assert "difference" in v["rows"]["mpc_terminal"] and "| mpc_terminal |" in r.stdout
    bench(
        "crossover", "--scales", "0.1", "1", "--trials", "2", "--realizations", "2",
        "--episodes", "4", "--only", "mpc", out=tmp_path,
    )  # fmt: skip
    lines = (tmp_path / "crossover.csv").read_text().splitlines()
    assert lines[0].startswith("scale,controller,mean_tracking_cost")
    assert [line.split(",")[:2] for line in lines[1:]] == [["0.1", "mpc"], ["1", "mpc"]]
    assert (tmp_path / "crossover.png").stat().st_size > 1000

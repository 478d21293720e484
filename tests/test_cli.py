"""The ``diffsim`` command line."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli

from diffsim_env import Simulator, cli, signals
from diffsim_env.viz import report

pypdf = pytest.importorskip("pypdf")


@pytest.mark.parametrize(
    ("problem", "seed"), [("empty", 0), ("dead_reckoning", 3), ("obstacles", 1)]
)
def test_simulate_writes_every_output(tmp_path: Path, problem: str, seed: int):
    out = run_cli(
        "simulate",
        "--problem",
        problem,
        "--output",
        "run",
        "--seed",
        str(seed),
        "--out-dir",
        str(tmp_path),
    )
    assert out.returncode == 0, out.stderr
    pdf, html = tmp_path / "visualize/run.pdf", tmp_path / "visualize/run.html"
    csv, js = tmp_path / "results/run.csv", tmp_path / "results/run.json"
    for f in (pdf, html, csv, js):
        assert f.is_file() and f.stat().st_size > 0, f
    # No staging leftovers.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results", "visualize"]

    sim = Simulator(problem, seed=seed)
    metrics = sim.run()
    log = sim.log()

    assert len(pypdf.PdfReader(pdf).pages) == len(report.SIMULATION_PAGES)

    header = csv.read_text().splitlines()[0].split(",")
    assert header == signals()
    table = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert table.shape == (sim.n_ticks, len(signals()))
    for j, name in enumerate(header):
        assert np.array_equal(table[:, j], log[name], equal_nan=True), name

    summary = json.loads(js.read_text())
    assert summary["metrics"] == metrics
    assert summary["seed"] == seed
    assert summary["problem_config"] == sim.problem.to_dict()

    text = html.read_text()
    assert "MeshCat" in text and "<script src=" not in text


def test_defaults_and_console_script(tmp_path: Path):
    exe = shutil.which("diffsim")
    if exe is None:
        pytest.skip("the diffsim console script is not on PATH")
    out = subprocess.run(
        [exe, "simulate", "--out-dir", str(tmp_path), "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "visualize/simulation_visualization.pdf").is_file()
    assert (tmp_path / "results/simulation_visualization.json").is_file()


def test_plan_writes_the_planner_plot(tmp_path: Path):
    out = run_cli("plan", "--problem", "figure_eight", "--output", "p8", "--out-dir", str(tmp_path))
    assert out.returncode == 0, out.stderr
    pdf = tmp_path / "visualize/p8.pdf"
    assert len(pypdf.PdfReader(pdf).pages) == len(report.PLAN_PAGES)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["simulate", "--problem", "nope"], "no bundled problem 'nope'"),
        (["simulate", "--problem", "missing.yaml"], "no such file"),
        (["simulate", "--seed", "-3"], "must be in [0, 2**64)"),
        (["simulate", "--seed", str(2**64)], "must be in [0, 2**64), got 18446744073709551616"),
        (["simulate", "--output", "a/b"], "plain file name"),
        (["plan", "--problem", "nope"], "no bundled problem"),
        (["fly"], "invalid choice"),
    ],
)
def test_errors_are_one_line_and_write_nothing(tmp_path: Path, args: list[str], message: str):
    out = run_cli(*args, "--out-dir", str(tmp_path)) if args != ["fly"] else run_cli(*args)
    assert out.returncode == 2
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert message in lines[-1], out.stderr
    if not out.stderr.startswith("usage"):
        assert len(lines) == 1, out.stderr
    assert not any(tmp_path.iterdir())


def test_bad_problem_file_names_the_field(tmp_path: Path):
    bad = tmp_path / "bad.yaml"
    text = (Path(__file__).parent / "data/seed_noisy.yaml").read_text()
    bad.write_text(text.replace("time_constant: 0.05", "time_constant: -0.1"))
    out = run_cli("simulate", "--problem", str(bad), "--out-dir", str(tmp_path / "out"))
    assert out.returncode == 2
    assert out.stderr.strip() == (
        "diffsim simulate: error: robot.time_constant: must be >= 0, got -0.1"
    )
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_a_failure_mid_run_leaves_no_half_written_outputs(tmp_path: Path, monkeypatch, capsys):
    import diffsim_env.viz.meshcat_html as mh

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(mh, "write_meshcat_html", boom)
    code = cli.main(["simulate", "--out-dir", str(tmp_path), "--quiet"])
    assert code == 2
    assert "disk full" in capsys.readouterr().err
    leftovers = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert leftovers == []


def test_a_blocked_output_path_prints_the_error_alone(tmp_path: Path):
    # 'visualize' is a file: the outputs cannot be moved into place after every stage ran.
    (tmp_path / "visualize").write_text("in the way")
    out = run_cli("simulate", "--problem", "ideal", "--out-dir", str(tmp_path))
    assert out.returncode == 2
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("diffsim simulate: error:"), out.stderr
    assert "steps in" not in out.stderr and out.stdout == ""


def test_a_reference_that_turns_faster_than_the_robot_is_warned_about(tmp_path: Path):
    cusp = str(Path(__file__).parent / "data/cusp.yaml")
    out = run_cli("simulate", "--problem", cusp, "--output", "cusp", "--out-dir", str(tmp_path))
    assert out.returncode == 0, out.stderr
    warnings = [line for line in out.stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1, out.stderr
    assert "turns faster than the robot can" in warnings[0]
    assert "3.11 rad" in warnings[0] and "t = 1.72 s" in warnings[0] and "0.50 rad" in warnings[0]
    text = " ".join(
        pypdf.PdfReader(tmp_path / "visualize/cusp.pdf").pages[0].extract_text().split()
    )
    assert "Warning: The reference turns faster than the robot can" in text
    out = run_cli("plan", "--problem", cusp, "--out-dir", str(tmp_path))
    assert out.returncode == 0 and "turns faster than the robot can" in out.stderr
    # A problem the robot can follow gets no warning.
    out = run_cli("simulate", "--problem", "feasible", "--out-dir", str(tmp_path))
    assert out.returncode == 0 and "warning" not in out.stderr, out.stderr


def test_a_failing_evaluate_prints_its_error_alone(tmp_path: Path):
    pytest.importorskip("stable_baselines3")
    (tmp_path / "results").write_text("in the way")
    out = run_cli(
        "evaluate", "--model", "ppo_gains", "--episodes", "3", "--no-replay",
        "--out-dir", str(tmp_path),
    )  # fmt: skip
    assert out.returncode == 2
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("diffsim evaluate: error:"), out.stderr


@pytest.mark.parametrize("name", ["sub/dir", "../../x", "..", ".", ""])
def test_evaluate_name_is_a_plain_name(tmp_path: Path, name: str):
    # Issue 33, point 2: --name is the base name of results/eval_NAME.json ...: a path there
    # wrote outside the outputs. Refused before the model is loaded, nothing written.
    pytest.importorskip("stable_baselines3")
    out = run_cli(
        "evaluate", "--model", "ppo_gains", "--episodes", "3", "--no-replay",
        "--out-dir", str(tmp_path), "--name", name,
    )  # fmt: skip
    assert out.returncode == 2, out.stderr
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("diffsim evaluate: error: --name: "), lines
    assert list(tmp_path.iterdir()) == []


def test_a_seed_is_any_64_bit_integer_and_no_more():
    assert cli._non_negative_int(str(2**64 - 1)) == 2**64 - 1
    assert cli._non_negative_int("0") == 0
    for bad in (2**64, -1):
        with pytest.raises(Exception, match=r"must be in \[0, 2\*\*64\)"):
            cli._non_negative_int(str(bad))

"""What a person reads: the PDF's summary page and its feasibility warning, frames with time
and cost, progress output in a log."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from conftest import run_cli

import diffsim_env
from diffsim_env.viz import report

pypdf = pytest.importorskip("pypdf")


def test_feasibility_numbers_of_the_default_problem():
    p = diffsim_env.load_problem("empty")
    f = report.feasibility(p)
    # The seed's default: the path needs about 2 m/s, the robot tops out at 0.016 * 40 m/s.
    assert f["ref_speed"] == pytest.approx(2.02, abs=0.01)
    assert f["robot_speed"] == pytest.approx(0.64)
    assert f["ref_wheel_speed"] > f["max_wheel_speed"] == 40.0
    # Its slow wheels cannot turn it as fast as the path does either (0.22 rad in a tick at
    # t = 1.71 s; 2 x 0.016 x 40 / 0.089 x 0.01 = 0.14 rad at most).
    assert f["too_fast"] and f["turns_too_fast"]
    assert f["heading_step"] == pytest.approx(0.216, abs=1e-3)
    assert f["heading_step_limit"] == pytest.approx(0.144, abs=1e-3)
    speed, turn = report.feasibility_warnings(f)
    assert "2.02 m/s" in speed and "0.64 m/s" in speed
    assert "0.22 rad" in turn and "0.14 rad" in turn
    q = diffsim_env.load_problem("feasible")
    assert report.feasibility_warnings(report.feasibility(q)) == []


def test_feasibility_sees_a_heading_step_the_analytic_turn_rate_misses():
    p = diffsim_env.load_problem(Path(__file__).parent / "data/cusp.yaml")
    f = p.feasibility()
    ref = p.reference()
    k = int(np.argmax(np.abs(np.diff(ref["theta"])))) + 1
    assert f["heading_step"] == pytest.approx(abs(ref["theta"][k] - ref["theta"][k - 1]))
    assert f["heading_step_time"] == pytest.approx(ref["t"][k])
    r = p.to_dict()["robot"]
    limit = 2 * r["wheel_radius"] * r["max_wheel_speed"] / r["base_diameter"] * p.dt
    assert f["heading_step_limit"] == pytest.approx(limit)
    assert f["heading_step"] > 6 * limit and f["turns_too_fast"] and not f["too_fast"]
    # The analytic omega next to the flip reads far below what the step needs per tick.
    assert np.abs(ref["omega"][k - 2 : k + 2]).max() * p.dt < f["heading_step"] / 3
    (warning,) = report.feasibility_warnings(f)
    assert "turns faster than the robot can" in warning


def _summary_text(tmp_path, problem):
    sim = diffsim_env.Simulator(problem, seed=0)
    metrics = sim.run()
    pdf = tmp_path / f"{problem}.pdf"
    report.write_simulation_pdf(pdf, sim.log(), sim.problem, metrics, title=problem)
    return " ".join(pypdf.PdfReader(pdf).pages[0].extract_text().split())


def test_summary_page_warns_only_when_the_robot_cannot_follow(tmp_path):
    text = _summary_text(tmp_path, "empty")
    assert "A differential-drive robot" in text and "tracking_cost" in text
    assert "cannot follow this reference" in text and "2.02 m/s" in text and "0.64 m/s" in text
    text = _summary_text(tmp_path, "feasible")
    assert "A differential-drive robot" in text and "cannot follow" not in text


def test_frames_show_time_and_cost():
    env = gym.make("diffsim_env:DiffDriveWheels-v0", render_mode="rgb_array", residual=True)
    env.reset(seed=0)
    for _ in range(20):
        env.step(np.zeros(2, np.float32))
    frame = env.render()
    r = env.unwrapped._renderer
    assert r._status.get_visible() and r._status.get_text().startswith("t =  0.20 s")
    assert "cost: mean" in r._status.get_text()
    plain = r.draw(env.unwrapped.pose, None, [], status=None)
    # The status box is drawn into the top-left corner of the frame.
    corner = (slice(0, 40), slice(0, 200))
    assert not np.array_equal(frame[corner], plain[corner])
    env.close()


def test_progress_in_a_log_is_one_line(tmp_path):
    out = run_cli("simulate", "--problem", "ideal", "--output", "p", "--out-dir", str(tmp_path))
    assert out.returncode == 0, out.stderr
    assert "\r" not in out.stderr  # no progress bar redrawn into the log
    assert out.stderr.count("steps in") == 1, out.stderr

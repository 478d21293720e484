"""What a person reads: the PDF's summary page and its feasibility warning, frames with time
and cost, progress output in a log."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import diffsim_env
from diffsim_env.viz import report

pypdf = pytest.importorskip("pypdf")


def test_feasibility_numbers_of_the_default_problem():
    p = diffsim_env.load_problem("empty")
    f = report.feasibility(p.to_dict(), p)
    # The seed's default: the path needs about 2 m/s, the robot tops out at 0.016 * 40 m/s.
    assert f["ref_speed"] == pytest.approx(2.02, abs=0.01)
    assert f["robot_speed"] == pytest.approx(0.64)
    assert f["ref_wheel_speed"] > f["max_wheel_speed"] == 40.0
    warning = report.feasibility_warning(f)
    assert "2.02 m/s" in warning and "0.64 m/s" in warning
    q = diffsim_env.load_problem("feasible")
    assert report.feasibility_warning(report.feasibility(q.to_dict(), q)) is None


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
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "diffsim_env",
            "simulate",
            "--problem",
            "ideal",
            "--output",
            "p",
            "--out-dir",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert "\r" not in out.stderr  # no progress bar redrawn into the log
    assert out.stderr.count("steps in") == 1, out.stderr

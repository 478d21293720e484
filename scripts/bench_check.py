"""The model check's false alarms and detection, on the stand-in robot (written apart from
diffsim's model), and the grown model's accuracy.

Run: ``.venv/bin/python scripts/bench_check.py [--logs N] [--quick]``; prints the table and
writes ``docs/assets/bench_check.json``. Each cell drives ``--logs`` (default 100) 500-tick
runs of ``peer_default``'s track on a stand-in robot drawn at random (radius and base 0.8-1.25x
the model's, time constant 0.03-0.15 s, slip 0-0.2) with one structure of another kind, then
runs ``diffsim_env.identify`` on each log and counts the logs whose model check fails.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import sys
import tempfile
import time
import zlib
from pathlib import Path

import numpy as np

import diffsim_env as de
from diffsim_env.bench import machine as bench_machine
from diffsim_env.identify import DEFAULT_PARAMETERS, NOISE_PARAMETERS, identify
from diffsim_env.plants.example import drive

ROOT = Path(__file__).resolve().parent.parent
PROBLEM = "peer_default"
DELAY = "robot.delay_ticks"
DAMPING = "robot.motor_damping"
IDENTIFY = (sys.executable, "-m", "diffsim_env", "identify")


def draw_robot(rng: np.random.Generator, noise: bool) -> dict:
    """A problem dict: peer_default's experiment on a robot drawn across a range of robots
    (and, with ``noise``, sensors 0.5-2x noisier or quieter than the data sheet)."""
    d = de.load_problem(PROBLEM).to_dict()
    r = d["robot"]
    r["wheel_radius"] *= rng.uniform(0.8, 1.25)
    r["base_diameter"] *= rng.uniform(0.8, 1.25)
    r["time_constant"] = rng.uniform(0.03, 0.15)
    r["slip_r"] = r["slip_l"] = rng.uniform(0.0, 0.2)
    e = d["estimator"]
    d["sensors"] = {
        n: e[n] * (rng.uniform(0.5, 2.0) if noise else 1.0)
        for n in ("enc_angle_noise", "noise_pos", "noise_angle")
    }
    return d


def cells(rng: np.random.Generator) -> dict:
    """Each cell: (settings drawn per log, identified parameters, noise drawn, a mismatch)."""
    u = rng.uniform
    own = tuple(DEFAULT_PARAMETERS)
    return {
        "own structure": (lambda d: {}, own, False, False),
        "own structure, noise fitted": (
            lambda d: {},
            (*own, *NOISE_PARAMETERS),
            True,
            False,
        ),
        "pose sensor at 20-50 Hz": (lambda d: {"pose_rate_hz": u(20, 50)}, own, False, False),
        "delay 0-60 ms, delay fitted": (
            lambda d: {"delay_ms": 10.0 * rng.integers(0, 7)},
            (*own, DELAY),
            False,
            False,
        ),
        "delay 20-40 ms": (lambda d: {"delay_ms": u(20, 40)}, own, False, True),
        "delay 40-60 ms": (lambda d: {"delay_ms": u(40, 60)}, own, False, True),
        "second-order motor, damping 0.5-0.7": (
            lambda d: {"motor": (motor_hz(d), u(0.5, 0.7))},
            own,
            False,
            True,
        ),
        "second-order motor, damping 0.3-0.5": (
            lambda d: {"motor": (motor_hz(d), u(0.3, 0.5))},
            own,
            False,
            True,
        ),
        "second-order motor, damping 0.3-0.7, damping fitted": (
            lambda d: {"motor": (motor_hz(d), u(0.3, 0.7))},
            (*own, DAMPING),
            False,
            False,
        ),
        "deadzone 2-6 %": (lambda d: {"deadzone": u(0.02, 0.06)}, own, False, True),
        "deadzone 6-10 %": (lambda d: {"deadzone": u(0.06, 0.10)}, own, False, True),
        "slip growing with speed, 0.005-0.01 per rad/s": (
            lambda d: {"slip_per_speed": u(0.005, 0.01)},
            own,
            False,
            True,
        ),
        "slip growing with speed, 0.01-0.02 per rad/s": (
            lambda d: {"slip_per_speed": u(0.01, 0.02)},
            own,
            False,
            True,
        ),
        "unequal wheels, 1-3 %": (
            lambda d: {"wheel_scale": scale(u(0.01, 0.03))},
            own,
            False,
            True,
        ),
        "unequal wheels, 3-5 %": (
            lambda d: {"wheel_scale": scale(u(0.03, 0.05))},
            own,
            False,
            True,
        ),
        "pose 20-35 ms late": (lambda d: {"pose_latency_ms": u(20, 35)}, own, False, True),
        "pose 35-50 ms late": (lambda d: {"pose_latency_ms": u(35, 50)}, own, False, True),
    }


def motor_hz(d: dict) -> float:
    """The second-order motor's natural frequency of the drawn time constant (w = 1 / tau)."""
    return 1.0 / (2.0 * math.pi * d["robot"]["time_constant"])


def scale(a: float) -> tuple[float, float]:
    return (1.0 + a / 2.0, 1.0 - a / 2.0)


def run_cell(name: str, cell: tuple, n: int, seed: int, tmp: Path) -> dict:
    settings, params, noise, mismatch = cell
    rng = np.random.default_rng([seed, zlib.crc32(name.encode())])
    failed, tests, delay_hits, errors, seconds = 0, {}, [], [], []
    exp_path = tmp / "exp.yaml"
    robot_path = tmp / "robot.yaml"
    log = tmp / "log.csv"
    for _ in range(n):
        d = draw_robot(rng, noise)
        kw = settings(d)
        de.load_problem(d)  # valid
        robot_path.write_text(de.load_problem(d).to_yaml())
        exp = de.load_problem(PROBLEM).to_dict()
        exp["estimator"].update(d["sensors"] if not noise else {})
        exp_path.write_text(de.load_problem(exp).to_yaml())
        with contextlib.redirect_stdout(io.StringIO()):
            drive(exp_path, log, robot=robot_path, seed=int(rng.integers(2**31)), **kw)
        t0 = time.perf_counter()
        res = identify(exp_path, [log], list(params))
        seconds.append(time.perf_counter() - t0)
        mc = res["model_check"]
        failed += not mc["model_fits"]
        for t, v in mc["tests"].items():
            tests[t] = tests.get(t, 0) + (not v["pass"])
        if DELAY in params:
            delay_hits.append(res["delay_ticks"] == round(kw["delay_ms"] / 10.0))
        if DELAY in params or DAMPING in params:
            r = d["robot"]
            truth = [r["wheel_radius"], r["base_diameter"], r["time_constant"]]
            got = res["values"][:3]
            if DAMPING in params:
                truth.append(kw["motor"][1])
                got.append(res["estimates"][DAMPING]["value"])
            errors.append([abs(v / t - 1) for v, t in zip(got, truth, strict=True)])
    out = {
        "cell": name,
        "logs": n,
        "mismatch": mismatch,
        "failed": failed,
        "rate": failed / n,
        "tests_failed": tests,
        "identify_seconds_median": float(np.median(seconds)),
    }
    if delay_hits:
        out["delay_to_the_tick"] = float(np.mean(delay_hits))
    if errors:
        e = np.median(np.array(errors), axis=0)
        names = ("wheel_radius", "base_diameter", "time_constant", "motor_damping")
        out["median_rel_error"] = {n: float(v) for n, v in zip(names, e, strict=False)}
    return out


def timing(repeats: int, tmp: Path) -> dict:
    """``diffsim identify``'s whole command on a 500-tick log (medians of ``repeats``), and the
    check's share: the core's fit with and without its 200 bootstrap simulations."""
    import subprocess

    import diffsim_env._core as core
    from diffsim_env.identify import experiment_array, read_log

    log = tmp / "timing.csv"
    with contextlib.redirect_stdout(io.StringIO()):
        drive(PROBLEM, log, seed=1)
    cli = []
    for i in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(
            [
                *IDENTIFY,
                str(log),
                "--problem",
                PROBLEM,
                "--output",
                str(tmp / f"out{i}"),
                "--quiet",
            ],
            check=True,
        )
        cli.append(time.perf_counter() - t0)
    p = de.load_problem(PROBLEM)
    exp = experiment_array(read_log(log), p.dt)
    with_check, without = [], []
    for _ in range(repeats):
        for reps, acc in ((200, with_check), (0, without)):
            t0 = time.perf_counter()
            core.identify(p, [exp], None, None, 6, None, reps)
            acc.append(time.perf_counter() - t0)
    return {
        "cli_seconds_median": float(np.median(cli)),
        "core_seconds_median": float(np.median(with_check)),
        "core_without_check_seconds_median": float(np.median(without)),
        "repeats": repeats,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--logs", type=int, default=100)
    ap.add_argument("--quick", action="store_true", help="10 logs per cell")
    ap.add_argument("--seed", type=int, default=32)
    ap.add_argument("--only", nargs="*", help="cells whose name contains one of these")
    ap.add_argument("--timing", type=int, default=5, help="repeats of the timing (0: none)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "assets" / "bench_check.json"))
    a = ap.parse_args()
    n = 10 if a.quick else a.logs
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for name, cell in cells(np.random.default_rng(a.seed)).items():
            if a.only and not any(o in name for o in a.only):
                continue
            t0 = time.perf_counter()
            row = run_cell(name, cell, n, a.seed, Path(d))
            row["wall_seconds"] = time.perf_counter() - t0
            rows.append(row)
            what = "detected" if row["mismatch"] else "false alarms"
            extra = ""
            if "median_rel_error" in row:
                e = row["median_rel_error"]
                extra = (
                    (
                        f"; delay to the tick {100 * row['delay_to_the_tick']:.0f} %"
                        if "delay_to_the_tick" in row
                        else ""
                    )
                    + "; median errors "
                    + ", ".join(f"{n} {100 * v:.2f} %" for n, v in e.items())
                )
            print(
                f"{name:<48} {what:>12} {row['failed']:>4}/{n} ({100 * row['rate']:.0f} %){extra}",
                flush=True,
            )
        times = timing(a.timing, Path(d)) if a.timing else None
    if times:
        print(
            f"identify's whole command on a 500-tick log: {times['cli_seconds_median']:.2f} s "
            f"(median of {a.timing}); the core's fit {times['core_seconds_median']:.3f} s with "
            f"the check, {times['core_without_check_seconds_median']:.3f} s without"
        )
    out = {
        "machine": bench_machine(),
        "timing": times,
        "command": "python scripts/bench_check.py " + " ".join(sys.argv[1:]),
        "problem": PROBLEM,
        "cells": rows,
    }
    Path(a.out).write_text(json.dumps(out, indent=1))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()

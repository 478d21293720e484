"""The example plant's loop in real time, and ``Onboard.step`` against ``Simulator.tick``.

1. **Cost** (not in real time), for each problem (``empty``: EKF and the geometric law;
   ``random_tracks_mpc`` episode 0: MPC): a simulator's episode is recorded once, then, in one
   process, alternating which goes first, ``--repeats`` times:

   - ``Simulator.tick``: a whole episode of ``Simulator(problem, log=False).tick()`` (the
     robot, the sensors, the filter, the reference, the law);
   - ``Onboard.step``: the same episode of ``Onboard(problem).step(encoders, measurement)``
     fed the recorded sensor stream (the filter, the reference, the law: what a robot runs).

   Each is the time per call in microseconds, the median of the runs; ``ratio`` is Onboard's
   over the simulator's (issue 31 asks for at most 1.5).

2. **Real time**: the example plant (``diffsim_env.plants.example.drive``, its stand-in robot
   with every setting off) at 100 Hz for ``--seconds`` of wall-clock time on ``empty``
   stretched to that length: the missed deadlines and ``Onboard.step``'s median, p99 and
   worst latency.

    python scripts/bench_plant.py                  # 600 s of real time (10 minutes)
    python scripts/bench_plant.py --seconds 20     # a quick check
    python scripts/bench_plant.py --no-realtime    # the cost only

``--json PATH`` writes the figures.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

import diffsim_env
from diffsim_env.plants import example

PROBLEMS = ("empty", "random_tracks_mpc")


def _problem(name: str) -> Any:
    """A bundled problem, a randomized one's episode 0 (a robot runs one task)."""
    p = diffsim_env.load_problem(name)
    return p.episode(0) if p.randomized else p


def _stream(problem: Any) -> list[tuple[tuple[float, float], tuple[float, float, float]]]:
    """The sensor stream of a simulated episode: ``(encoders, measurement)`` per tick."""
    sim = diffsim_env.Simulator(problem, seed=0)
    sim.run()
    log = sim.log()
    enc = np.column_stack([log["ur_hat"], log["ul_hat"]]).tolist()
    meas = np.column_stack([log["meas_x"], log["meas_y"], log["meas_theta"]]).tolist()
    return [(tuple(e), tuple(m)) for e, m in zip(enc, meas, strict=True)]


def _sim_us(problem: Any) -> float:
    """Microseconds per ``Simulator.tick`` over one episode."""
    sim = diffsim_env.Simulator(problem, seed=0, log=False)
    n = sim.n_ticks
    t0 = time.perf_counter()
    while not sim.done:
        sim.tick()
    return (time.perf_counter() - t0) / n * 1e6


def _onboard_us(problem: Any, stream: list) -> float:
    """Microseconds per ``Onboard.step`` over one episode of ``stream``."""
    onboard = diffsim_env.Onboard(problem, log=False)
    step = onboard.step
    t0 = time.perf_counter()
    for encoders, measurement in stream:
        step(encoders, measurement)
    return (time.perf_counter() - t0) / len(stream) * 1e6


def cost(names: tuple[str, ...], repeats: int) -> list[dict[str, Any]]:
    """The per-call cost of both, medians of ``repeats`` alternating runs."""
    out = []
    for name in names:
        problem = _problem(name)
        stream = _stream(problem)
        _sim_us(problem), _onboard_us(problem, stream)  # warm up
        sims, onboards = [], []
        for r in range(repeats):
            for which in ("sim", "onboard") if r % 2 == 0 else ("onboard", "sim"):
                if which == "sim":
                    sims.append(_sim_us(problem))
                else:
                    onboards.append(_onboard_us(problem, stream))
        s, o = statistics.median(sims), statistics.median(onboards)
        out.append(
            {
                "problem": name,
                "controller": problem.controller_type,
                "ticks": len(stream),
                "simulator_tick_us": s,
                "onboard_step_us": o,
                "ratio": o / s,
                "runs": repeats,
            }
        )
    return out


def policy_cost(name: str, problem: str, repeats: int) -> dict[str, Any]:
    """``Onboard.step`` with a shipped SB3 policy on a task of its problem: the whole step
    (sense, observation, the policy's forward pass, act) and the policy's share, medians of
    ``repeats`` episodes (a decision every ``decision_ticks`` ticks)."""
    task = _problem(problem)
    stream = _stream(task)
    steps, shares = [], []
    for _ in range(repeats + 1):  # the first warms up
        onboard = diffsim_env.Onboard(task, policy=name, log=False)
        act, spent = onboard.policy.act, [0.0]

        def timed(obs: Any, act: Any = act, spent: list[float] = spent) -> Any:
            t = time.perf_counter()
            out = act(obs)
            spent[0] += time.perf_counter() - t
            return out

        onboard.policy.act = timed
        t0 = time.perf_counter()
        for encoders, measurement in stream:
            onboard.step(encoders, measurement)
        total = time.perf_counter() - t0
        steps.append(total / len(stream) * 1e6)
        shares.append(spent[0] / total)
    return {
        "policy": name,
        "problem": problem,
        "ticks": len(stream),
        "step_us": statistics.median(steps[1:]),
        "policy_share": statistics.median(shares[1:]),
        "runs": repeats,
    }


def realtime(seconds: float) -> dict[str, Any]:
    """The example plant at 100 Hz in real time for ``seconds``."""
    d = diffsim_env.load_problem("empty").to_dict()
    d["sim_time"] = float(seconds)
    with tempfile.TemporaryDirectory() as tmp:
        exp = Path(tmp) / "bench.yaml"
        exp.write_text(diffsim_env.load_problem(d).to_yaml())
        r = example.drive(exp, Path(tmp) / "bench_robot.csv", realtime=True)
    us = r.step_s * 1e6
    return {
        "seconds": seconds,
        "rate_hz": 1.0 / d["time_step"],
        "ticks": r.ticks,
        "missed_deadlines": r.missed,
        "step_median_us": float(np.median(us)),
        "step_p99_us": float(np.percentile(us, 99)),
        "step_worst_us": float(us.max()),
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its tables."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=600.0, help="real-time run's length (s)")
    ap.add_argument("--repeats", type=int, default=7, help="alternating runs of the cost")
    ap.add_argument("--no-realtime", action="store_true", help="the cost only")
    ap.add_argument("--json", type=Path, help="write the figures here")
    args = ap.parse_args(argv)
    if not args.seconds > 0:
        ap.error(f"--seconds: must be > 0, got {args.seconds}")
    if args.repeats < 1:
        ap.error(f"--repeats: must be >= 1, got {args.repeats}")
    result: dict[str, Any] = {"python": sys.version.split()[0], "machine": platform.machine()}
    result["cost"] = cost(PROBLEMS, args.repeats)
    print("| problem | law | Simulator.tick (us) | Onboard.step (us) | ratio |")
    print("| --- | --- | ---: | ---: | ---: |")
    for c in result["cost"]:
        print(
            f"| {c['problem']} | {c['controller']} | {c['simulator_tick_us']:.2f} | "
            f"{c['onboard_step_us']:.2f} | {c['ratio']:.2f} |"
        )
    result["policy"] = [
        policy_cost("ppo_residual", "random_tracks_tuned", args.repeats),
        policy_cost("ppo_gains", "random_tracks", args.repeats),
    ]
    print("\n| policy | ticks | Onboard.step with the policy (us) | the policy's share |")
    print("| --- | ---: | ---: | ---: |")
    for c in result["policy"]:
        print(f"| {c['policy']} | {c['ticks']} | {c['step_us']:.1f} | {c['policy_share']:.0%} |")
    if not args.no_realtime:
        print(f"\nreal time: the example plant at 100 Hz for {args.seconds:g} s ...", flush=True)
        rt = realtime(args.seconds)
        result["realtime"] = rt
        print("| ticks | missed deadlines | step median (us) | p99 (us) | worst (us) |")
        print("| ---: | ---: | ---: | ---: | ---: |")
        print(
            f"| {rt['ticks']} | {rt['missed_deadlines']} | {rt['step_median_us']:.0f} | "
            f"{rt['step_p99_us']:.0f} | {rt['step_worst_us']:.0f} |"
        )
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

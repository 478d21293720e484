"""The vector environment against the bare simulation it wraps, and CartPole alongside.

For each case (wheel commands on ``empty``, gain scheduling on ``empty``, a residual policy on
the MPC problem ``random_tracks_mpc``) and each N, measured in one process, alternating the
compared runs, medians of ``--repeats`` runs:

- ``env steps/s``: ``gymnasium.make_vec(id, num_envs=N)`` (its defaults: NextStep autoreset,
  copies of the outputs) stepped with fixed random actions;
- ``env ticks/s``: steps/s times ``decision_ticks`` (1 for wheels, 10 for gains);
- ``rollout ticks/s``: ``batch_rollout`` of N whole episodes (one seed each) with the
  problem's controller on the same threads (the bare tick, no environment);
- ``ratio``: env ticks/s / rollout ticks/s at the same N;
- ``fixed us``: the time of one step call minus what its ticks cost at the rollout's rate:
  what the Python layer, the binding and the thread hand-off add per call;
- CartPole: ``gymnasium.make_vec("CartPole-v1", vectorization_mode="vector_entry_point")``.

    python scripts/bench_vector.py --repeats 5

``--against DIR`` compares with another build installed into DIR (``pip install --no-deps
--target DIR OTHER.whl``): every measurement runs in a fresh process, once with each build,
the order alternating between repeats, and the table gives both side by side. There, a
measurement's env steps/s is the better of two back to back in its fresh process (the first
also warms it up), against one rollout measurement.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np

import diffsim_env
from diffsim_env.vector import batch_rollout

CASES = {
    "wheels": ("diffsim_env:DiffDriveWheels-v0", {"problem": "empty"}, 1),
    "gains": ("diffsim_env:DiffDriveGains-v0", {"problem": "empty"}, 10),
    "mpc": (
        "diffsim_env:DiffDriveWheels-v0",
        {"problem": "random_tracks_mpc", "residual": True},
        1,
    ),
}


def _steps(envs, actions: np.ndarray, seconds: float) -> float:
    """Steps (of all sub-environments) per second of ``envs`` over about ``seconds`` (after a warm-up of 2 steps)."""
    envs.reset(seed=0)
    k = len(actions)
    for i in range(2):
        envs.step(actions[i])
    n, t0 = 0, time.perf_counter()
    while True:
        envs.step(actions[n % k])
        n += 1
        if n % 8 == 0 or n < 8:
            dt = time.perf_counter() - t0
            if dt >= seconds and n >= 2:
                return n * envs.num_envs / dt


def env_rate(case: str, n: int, seconds: float) -> float:
    env_id, kwargs, _ = CASES[case]
    envs = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    rng = np.random.default_rng(0)
    k = max(8, min(256, 65536 // n))
    actions = rng.uniform(-1, 1, (k, *envs.action_space.shape)).astype(np.float32)
    rate = _steps(envs, actions, seconds)
    envs.close()
    return rate


def cartpole_rate(n: int, seconds: float) -> float:
    envs = gym.make_vec("CartPole-v1", num_envs=n, vectorization_mode="vector_entry_point")
    rng = np.random.default_rng(0)
    k = max(8, min(256, 65536 // n))
    actions = rng.integers(0, 2, (k, n))
    rate = _steps(envs, actions, seconds)
    envs.close()
    return rate


def rollout_rate(case: str, n: int, seconds: float) -> float:
    """Ticks per second of ``batch_rollout`` over N whole episodes (fewer where N episodes
    would take much longer than ``seconds``: the MPC problem, for which the step's own cost is
    the same at any N)."""
    _, kwargs, _ = CASES[case]
    p = diffsim_env.load_problem(kwargs["problem"])
    t0 = time.perf_counter()
    out = batch_rollout(p, None, np.arange(1_000_000, 1_000_016, dtype=np.uint64))
    rate = int(out["ticks"].sum()) / (time.perf_counter() - t0)
    m = int(min(n, max(16, rate * seconds / p.n_ticks)))
    total, t_all, seed = 0, 0.0, 0
    while t_all < seconds or total == 0:
        seeds = np.arange(seed, seed + m, dtype=np.uint64)
        seed += m
        t0 = time.perf_counter()
        out = batch_rollout(p, None, seeds)
        t_all += time.perf_counter() - t0
        total += int(out["ticks"].sum())
    return total / t_all


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[16, 64, 1024, 8192])
    ap.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=0.5)
    ap.add_argument("--json", help="also write the medians to this file")
    ap.add_argument("--table", help="only print the table of a file written by --json")
    ap.add_argument("--against", metavar="DIR", help="compare with the build installed in DIR")
    ap.add_argument("--one", nargs=2, metavar=("CASE", "N"), help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.one:
        case, n = a.one[0], int(a.one[1])
        env = max(env_rate(case, n, a.seconds), env_rate(case, n, a.seconds))
        roll = rollout_rate(case, n, a.seconds)
        print(json.dumps({"env": env, "roll": roll, "cart": cartpole_rate(n, a.seconds)}))
        return
    if a.against:
        compare(a)
        return
    if a.table:
        with open(a.table) as f:
            saved = json.load(f)["runs"]
        runs = {}
        for k, v in saved.items():
            kind, case, n = k.split("/")
            runs[(kind, case, int(n))] = v
        table(runs, a.cases, a.sizes)
        return
    print(f"# {os.cpu_count()} CPUs, load average {os.getloadavg()}")
    runs: dict[tuple[str, str, int], list[float]] = {}
    for r in range(a.repeats):
        for n in a.sizes:
            # Alternate the compared runs within each repeat.
            for case in a.cases:
                runs.setdefault(("env", case, n), []).append(env_rate(case, n, a.seconds))
                runs.setdefault(("rollout", case, n), []).append(rollout_rate(case, n, a.seconds))
            runs.setdefault(("cartpole", "", n), []).append(cartpole_rate(n, a.seconds))
        print(f"# repeat {r + 1}/{a.repeats} done, load average {os.getloadavg()}", flush=True)
    rows = table(runs, a.cases, a.sizes)
    print(f"\n# load average at the end {os.getloadavg()}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(
                {"rows": rows, "runs": {"/".join(map(str, k)): v for k, v in runs.items()}}, f
            )


def table(runs: dict[tuple[str, str, int], list[float]], cases, sizes) -> list[dict]:
    """Print the table of the medians of ``runs``; returns its rows."""
    med = {k: statistics.median(v) for k, v in runs.items()}
    print()
    print(
        "| case | N | env steps/s | env ticks/s | rollout ticks/s | ratio | fixed us/call "
        "| CartPole steps/s | env / CartPole |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    rows = []
    for case in cases:
        d = CASES[case][2]
        for n in sizes:
            steps = med[("env", case, n)]
            roll = med[("rollout", case, n)]
            cart = med[("cartpole", "", n)]
            call_us = n / steps * 1e6
            sim_us = n * d / roll * 1e6
            row = {
                "case": case,
                "n": n,
                "env_steps_per_s": steps,
                "env_ticks_per_s": steps * d,
                "rollout_ticks_per_s": roll,
                "ratio": steps * d / roll,
                "fixed_us": call_us - sim_us,
                "cartpole_steps_per_s": cart,
            }
            rows.append(row)
            print(
                f"| {case} | {n} | {steps / 1e6:.3f} M | {steps * d / 1e6:.3f} M "
                f"| {roll / 1e6:.3f} M | {steps * d / roll:.2f} | {call_us - sim_us:.1f} "
                f"| {cart / 1e6:.3f} M | {steps / cart:.2f} |"
            )
    return rows


def compare(a: argparse.Namespace) -> None:
    """Each measurement in a fresh process with this build and with the one in
    ``a.against``, alternating; prints the medians side by side."""
    builds = {"before": a.against, "after": None}
    runs: dict[tuple[str, str, int], list[dict]] = {}
    print(f"# {os.cpu_count()} CPUs, load average {os.getloadavg()}")
    for r in range(a.repeats):
        order = list(builds) if r % 2 == 0 else list(builds)[::-1]
        for case in a.cases:
            for n in a.sizes:
                for who in order:
                    env = dict(os.environ)
                    if builds[who]:
                        env["PYTHONPATH"] = builds[who]
                    cmd = [sys.executable, os.path.abspath(__file__), "--one", case, str(n)]
                    cmd += ["--seconds", str(a.seconds)]
                    # From a neutral directory, so that a clone's diffsim_env/ is not imported.
                    out = subprocess.run(
                        cmd, capture_output=True, text=True, env=env, cwd="/", check=True
                    )
                    runs.setdefault((who, case, n), []).append(json.loads(out.stdout))
        print(f"# repeat {r + 1}/{a.repeats} done, load average {os.getloadavg()}", flush=True)
    med = statistics.median
    print()
    print(
        "| case | N | env steps/s before | after | ratio to batch_rollout before | after "
        "| fixed us/call before | after | env / CartPole before | after |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for case in a.cases:
        d = CASES[case][2]
        for n in a.sizes:
            cols = []
            for who in builds:
                xs = runs[(who, case, n)]
                steps, roll = med(x["env"] for x in xs), med(x["roll"] for x in xs)
                cart = med(x["cart"] for x in xs)
                ratio = med(x["env"] * d / x["roll"] for x in xs)
                cols.append((steps, ratio, n / steps * 1e6 - n * d / roll * 1e6, steps / cart))
            (s0, r0, f0, c0), (s1, r1, f1, c1) = cols
            print(
                f"| {case} | {n} | {s0 / 1e6:.3f} M | {s1 / 1e6:.3f} M | {r0:.2f} | **{r1:.2f}** "
                f"| {f0:.1f} | {f1:.1f} | {c0:.2f} | {c1:.2f} |"
            )


if __name__ == "__main__":
    main()

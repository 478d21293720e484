"""Benchmark the tuners of `diffsim tune` against each other, and the command as a user runs it.

Samplers (the default): the gradient sampler (L-BFGS-B, and Adam) against Optuna's GP, TPE
and CMA-ES at equal wall time: every run is ``fit`` with the same time budget (``timeout``,
no trial limit) on the same training realizations, then the held-out relative improvement of
the tuned gains over the given ones on the same held-out seeds (``tune.heldout``), on the
benchmark problems (``tune_benchmark``, ``random_tracks``) and a problem none of the tuners
was run on while they were developed (``obstacles``, a slalom), for both costs (aligned and legacy). Runs alternate
sampler by sampler (the order rotated every repeat), so that every sampler meets the same
machine load; each repeat is another study seed (other training seeds). Medians over the
repeats. Before timing, every sampler runs once (imports, Optuna's GP loads torch).

    python scripts/bench_tune.py [--repeats 3] [--budgets 2 6] [--output results/bench_tune_samplers.json]

Command (``--command``): the whole ``diffsim tune`` command (start-up, trials, held-out check),
its defaults against other settings, alternated run by run; the README's figure.

    python scripts/bench_tune.py --command [--repeats 5] [--output results/bench_tune.json]

The JAX peer's figure on tune_benchmark is -7.9 % (its tuned gains against the given ones);
the promise is to beat it within 10 s of wall time for the whole command.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from diffsim_env.bench import machine

#: Whole-command settings of ``--command``.
SETTINGS = {
    "defaults": [],
    "--sampler gp": ["--sampler", "gp"],
    "no time limit": ["--timeout", "0"],
    "defaults, --cost legacy": ["--cost", "legacy"],
    "--sampler gp, --cost legacy": ["--sampler", "gp", "--cost", "legacy"],
}

#: The tuners compared by the samplers benchmark: name -> ``fit`` arguments.
TUNERS = {
    "gradient (L-BFGS-B)": {"sampler": "gradient", "method": "lbfgs"},
    "gradient (Adam)": {"sampler": "gradient", "method": "adam"},
    "gp": {"sampler": "gp"},
    "tpe": {"sampler": "tpe"},
    "cmaes": {"sampler": "cmaes"},
}
#: The benchmark problems, then one that no tuner was run on while it was developed: the
#: slalom of ``obstacles``, where leaving the reference ends in a collision (which passes no
#: derivative).
PROBLEMS = ("tune_benchmark", "random_tracks", "obstacles")
COSTS = ("aligned", "legacy")


def run_once(extra: list[str]) -> dict[str, float]:
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        r = subprocess.run(
            [sys.executable, "-m", "diffsim_env", "tune", "--quiet", "--output", d, *extra],
            capture_output=True,
            text=True,
        )
        wall = time.perf_counter() - t0
        if r.returncode != 0:
            raise SystemExit(f"diffsim tune failed: {r.stderr}")
        s = json.loads((Path(d) / "summary.json").read_text())
    return {
        "wall_seconds": wall,
        "sampler": s["sampler"],
        "trials": s["trials_in_study"],
        "improvement": s["heldout"]["improvement"]["relative"],
        "ci95_high": s["heldout"]["improvement"]["difference"]["ci95"][1],
    }


def command(repeats: int, output: Path) -> None:
    """The whole command, its settings alternated run by run."""
    runs: dict[str, list[dict[str, Any]]] = {k: [] for k in SETTINGS}
    for _ in range(repeats):
        for name, extra in SETTINGS.items():  # alternated: the same load for each setting
            runs[name].append(run_once(extra))
    res: dict[str, Any] = {"machine": machine(), "repeats": repeats, "settings": {}}
    print(machine())
    print("| setting | sampler | wall [s] (median, min-max) | trials | held-out improvement |")
    print("|---|---|---|---|---|")
    for name, rs in runs.items():
        w = [r["wall_seconds"] for r in rs]
        imp = [r["improvement"] for r in rs]
        res["settings"][name] = {
            "args": SETTINGS[name],
            "sampler": rs[0]["sampler"],
            "wall_seconds_median": statistics.median(w),
            "wall_seconds": w,
            "trials_median": statistics.median(r["trials"] for r in rs),
            "improvement_median": statistics.median(imp),
            "improvement": imp,
            "all_significant": all(r["ci95_high"] < 0 for r in rs),
        }
        print(
            f"| {name} | {rs[0]['sampler']} | {statistics.median(w):.1f} "
            f"({min(w):.1f}-{max(w):.1f}) | {statistics.median(r['trials'] for r in rs):.0f} | "
            f"{100 * statistics.median(imp):.1f}% (min {100 * min(imp):.1f}%) |"
        )
    write(res, output)


def tune_run(
    problem: str, cost: str, tuner: str, budget: float, seed: int, realizations: int, n_ho: int
) -> dict[str, Any]:
    """One ``fit`` at the time budget, then the held-out check of its gains."""
    from diffsim_env import load_problem
    from diffsim_env.tune import COSTS as METRICS
    from diffsim_env.tune import fit, heldout, training_seeds

    p = load_problem(problem)
    seeds = training_seeds(seed, realizations)
    r = fit(p, seeds, cost=cost, trials=10**9, timeout=budget, seed=seed, **TUNERS[tuner])
    ho = heldout(p, {"given": list(p.gains), "tuned": r["values"]}, n_ho, metric=METRICS[cost])
    imp = ho["improvement"]
    return {
        "seed": seed,
        "wall_seconds": r["wall"],
        "trials": r["evaluations"],
        "training_change": r["cost"] / r["start_cost"] - 1,
        # The change of the mean cost on the held-out seeds (negative: better than given).
        "heldout_change": -imp["relative"],
        "heldout_ci95_high": imp["difference"]["ci95"][1],
        "values": r["values"],
    }


def samplers(
    repeats: int, budgets: list[float], realizations: int, n_ho: int, output: Path
) -> None:
    """Every tuner at every budget, alternated run by run; a table of medians."""
    names = list(TUNERS)
    t_start = time.perf_counter()
    for t in names:  # warm-up: imports (torch for the GP) and first calls, untimed
        tune_run("tune_benchmark", "aligned", t, 0.3, 999, 4, 4)
    runs: dict[str, list[dict[str, Any]]] = {}
    for rep in range(repeats):
        order = names[rep % len(names) :] + names[: rep % len(names)]
        for problem in PROBLEMS:
            for cost in COSTS:
                for budget in budgets:
                    for t in order:
                        key = f"{problem}|{cost}|{budget:g}|{t}"
                        r = tune_run(problem, cost, t, budget, rep, realizations, n_ho)
                        runs.setdefault(key, []).append(r)
                        print(
                            f"  repeat {rep} {problem} {cost} {budget:g}s {t}: "
                            f"{100 * r['heldout_change']:+.1f}% ({r['trials']} trials, "
                            f"{r['wall_seconds']:.1f} s)",
                            file=sys.stderr,
                        )
    m = machine()
    res: dict[str, Any] = {
        "machine": m,
        "repeats": repeats,
        "budgets_seconds": budgets,
        "realizations": realizations,
        "heldout_seeds": n_ho,
        "tuners": TUNERS,
        "results": {},
        "best_median": {},
        "total_seconds": None,
    }
    print(
        f"\nmachine: {m['cpu']}, {m['cores']} cores; {realizations} training realizations, "
        f"{n_ho} held-out seeds, medians of {repeats} study seeds, runs alternated"
    )
    print(
        "\n| problem | cost | budget [s] | tuner | held-out change (median, min-max) | "
        "training change | trials | wall [s] |"
    )
    print("|---|---|---|---|---|---|---|---|")
    wins: dict[str, int] = dict.fromkeys(names, 0)
    for problem in PROBLEMS:
        for cost in COSTS:
            for budget in budgets:
                block = {}
                for t in names:
                    rs = runs[f"{problem}|{cost}|{budget:g}|{t}"]
                    ho = [r["heldout_change"] for r in rs]
                    block[t] = {
                        "heldout_change_median": statistics.median(ho),
                        "heldout_change": ho,
                        "training_change_median": statistics.median(
                            r["training_change"] for r in rs
                        ),
                        "trials_median": statistics.median(r["trials"] for r in rs),
                        "wall_seconds_median": statistics.median(r["wall_seconds"] for r in rs),
                        "all_significant": all(r["heldout_ci95_high"] < 0 for r in rs),
                        "runs": rs,
                    }
                best = min(names, key=lambda t: block[t]["heldout_change_median"])
                wins[best] += 1
                res["results"][f"{problem}|{cost}|{budget:g}"] = block
                res["best_median"][f"{problem}|{cost}|{budget:g}"] = best
                for t in names:
                    b = block[t]
                    ho = b["heldout_change"]
                    mark = "**" if t == best else ""
                    print(
                        f"| {problem} | {cost} | {budget:g} | {t} | {mark}"
                        f"{100 * b['heldout_change_median']:+.2f}%{mark} "
                        f"({100 * min(ho):+.2f} to {100 * max(ho):+.2f}) | "
                        f"{100 * b['training_change_median']:+.2f}% | "
                        f"{b['trials_median']:.0f} | {b['wall_seconds_median']:.2f} |"
                    )
    res["wins"] = wins
    res["total_seconds"] = time.perf_counter() - t_start
    print(f"\nbest median held-out change, blocks won: {wins}")
    print(f"total {res['total_seconds']:.0f} s")
    write(res, output)


def write(res: dict[str, Any], output: Path) -> None:
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text(json.dumps(res, indent=2))
    print(f"wrote {output}")


def main() -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--command", action="store_true", help="the whole command's settings")
    p.add_argument("--repeats", type=int, default=None, help="default: 3 (--command: 5)")
    p.add_argument("--budgets", type=float, nargs="+", default=[2.0, 6.0], help="seconds")
    p.add_argument("--realizations", type=int, default=64)
    p.add_argument("--heldout", type=int, default=1000)
    p.add_argument("--output", default=None)
    a = p.parse_args()
    if a.command:
        command(a.repeats or 5, Path(a.output or "results/bench_tune.json"))
    else:
        out = Path(a.output or "results/bench_tune_samplers.json")
        samplers(a.repeats or 3, a.budgets, a.realizations, a.heldout, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

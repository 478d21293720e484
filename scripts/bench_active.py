"""Benchmark of the active-learning loop (``diffsim active``): the true cost on the plant of the
deployed controller against the number of plant experiments, for

  (a) the loop with designed experiments (criterion C);
  (b) the same loop with random candidate tracks;
  (c) Optuna (TPE) on the plant directly, one trial = one plant episode of the task;
  (d) the oracle: gains tuned on the true robot with the true model (a larger tuning budget);
  (e) tuning on the nominal model only (the loop's round 0);
  and, to choose the criterion, the loop with D-optimal experiments (``--procs dopt``);

on three hidden robots (scripts/bench_active/robot_*.yaml) and two tasks (the model's fixed
track; random tracks), over ``--seeds`` seeds per procedure. Every true cost is the mean over
the same ``--true-seeds`` plant episodes (common random numbers: paired across procedures).

    python scripts/bench_active.py --jobs 2 --output results/bench_active   # runs and resumes
    python scripts/bench_active.py --report-only --output results/bench_active
    python scripts/bench_active.py --timing        # wall time of `diffsim active --budget 3`

Results are appended to ``OUTPUT/runs.jsonl`` as each run ends, so an interrupted benchmark
resumes where it stopped. The report (``OUTPUT/table.md``, ``OUTPUT/summary.json``,
``OUTPUT/figure.png``) gives medians over seeds with 95 % bootstrap intervals, and paired
differences (a) - (b) per experiment count.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent / "bench_active"
ROBOTS = ("geometry", "dynamics", "noisy")
TASKS = {"fixed": HERE / "model.yaml", "tracks": HERE / "tracks.yaml"}
MODEL = HERE / "model.yaml"
BUDGET = 10
#: Optuna's checkpoints (plant episodes); the loop's are 0 .. BUDGET experiments.
OPTUNA_CHECKPOINTS = (1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 15, 20, 30, 50, 100, 200)
#: The oracle's tuning budget (the loop's: 40 evaluations on 16 realizations per round).
ORACLE_TRIALS, ORACLE_REALIZATIONS = 120, 64
OPTUNA_SEED0 = 25_000_000_000


def _plant(robot: str) -> Any:
    from diffsim_env.active import SimulatedPlant

    return SimulatedPlant(HERE / f"robot_{robot}.yaml")


def _true_cost(plant: Any, task: Any, belief: Any, gains: list[float], seeds: np.ndarray) -> float:
    from diffsim_env.active import task_on
    from diffsim_env.vector import batch_rollout

    deployed = plant.on(task_on(task, belief, gains))
    return float(batch_rollout(deployed, None, seeds, threads=1)["tracking_cost"][0].mean())


def run_job(job: dict[str, Any]) -> dict[str, Any]:
    """One procedure on one (robot, task, seed)."""
    os.environ.setdefault("RAYON_NUM_THREADS", "1")
    from diffsim_env.active import TRUE_SEED0, active_tune, task_on
    from diffsim_env.problem import load_problem
    from diffsim_env.tune import fit, training_seeds

    robot, task_name, proc, seed = job["robot"], job["task"], job["proc"], job["seed"]
    true_seeds = np.arange(job["true_seeds"], dtype=np.uint64) + np.uint64(TRUE_SEED0)
    task = load_problem(TASKS[task_name])
    plant = _plant(robot)
    t0 = time.perf_counter()
    out: dict[str, Any] = {**job}
    if proc in ("designed", "random", "dopt"):
        s = active_tune(
            plant,
            MODEL,
            task=TASKS[task_name],
            budget=BUDGET,
            seed=seed,
            output=None,
            criterion={"designed": "C", "random": "random", "dopt": "D"}[proc],
            true_seeds=job["true_seeds"],
            pdf=False,
        )
        out["curve"] = {r["experiments"]: r["true_cost"]["mean"] for r in s["rounds"]}
        out["predicted"] = {r["experiments"]: r["predicted_cost"]["mean"] for r in s["rounds"]}
        out["round_wall"] = [r["wall_seconds"] for r in s["rounds"]]
    elif proc == "oracle":
        belief = plant.true_model()
        res = fit(
            task_on(task, belief),
            training_seeds(seed, ORACLE_REALIZATIONS),
            trials=ORACLE_TRIALS,
            seed=seed,
        )
        out["cost"] = _true_cost(plant, task, belief, res["values"], true_seeds)
    elif proc == "optuna":
        out["curve"] = _optuna_on_plant(plant, task, seed, true_seeds)
    else:
        raise ValueError(proc)
    out["wall"] = time.perf_counter() - t0
    return out


def _optuna_on_plant(plant: Any, task: Any, seed: int, true_seeds: np.ndarray) -> dict[int, float]:
    """TPE over the gains (the tuner's box and opening design), one plant episode per trial
    (a new episode seed each: a real robot never repeats its noise); the deployed gains after
    n trials are the best trial's so far."""
    import optuna

    from diffsim_env.active import task_on
    from diffsim_env.problem import load_problem
    from diffsim_env.tune import bounds, initial_design, knobs, make_sampler
    from diffsim_env.vector import batch_rollout

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    nominal = load_problem(MODEL)
    names, given, _ = knobs(nominal)
    box = bounds(given, names)
    design = initial_design(given, box, names)
    st = optuna.create_study(sampler=make_sampler("tpe", seed, len(design)), direction="minimize")
    for d in design:
        st.enqueue_trial(d)
    deployed_task = plant.on(task_on(task, nominal))
    curve: dict[int, float] = {}
    last = max(OPTUNA_CHECKPOINTS)
    for n in range(1, last + 1):
        trial = st.ask()
        g = [trial.suggest_float(k, *box[k], log=True) for k in names]
        ep = np.array([OPTUNA_SEED0 + seed * 10_000 + n], dtype=np.uint64)
        c = float(batch_rollout(deployed_task, np.array(g), ep, threads=1)["tracking_cost"][0, 0])
        st.tell(trial, math.log(max(c, 1e-300)))
        if n in OPTUNA_CHECKPOINTS:
            best = [st.best_params[k] for k in names]
            curve[n] = _true_cost(plant, task, nominal, best, true_seeds)
    return curve


# ---------------------------------------------------------------------------------------------
# Report


def _median_ci(x: np.ndarray, rng: np.random.Generator, n_boot: int = 2000) -> list[float]:
    x = np.asarray(x, dtype=float)
    boots = np.median(rng.choice(x, size=(n_boot, len(x)), replace=True), axis=1)
    return [float(np.median(x)), float(np.quantile(boots, 0.025)), float(np.quantile(boots, 0.975))]


def _mean_ci(x: np.ndarray) -> list[float]:
    from diffsim_env.stats import mean_ci

    return list(mean_ci(np.asarray(x, dtype=float)))


def report(runs: list[dict[str, Any]], out: Path) -> dict[str, Any]:
    rng = np.random.default_rng(0)
    summary: dict[str, Any] = {}
    lines = []
    for task in TASKS:
        for robot in ROBOTS:
            rs = [r for r in runs if r["robot"] == robot and r["task"] == task]
            if not rs:
                continue
            key = f"{robot}/{task}"
            res: dict[str, Any] = {}
            oracle = np.array([r["cost"] for r in rs if r["proc"] == "oracle"])
            if len(oracle):
                res["oracle"] = _median_ci(oracle, rng)
            for proc in ("designed", "random", "dopt", "optuna"):
                by_seed = {r["seed"]: r["curve"] for r in rs if r["proc"] == proc}
                if not by_seed:
                    continue
                counts = sorted({int(k) for c in by_seed.values() for k in c})
                res[proc] = {
                    n: _median_ci(np.array([c[str(n)] for c in by_seed.values()]), rng)
                    for n in counts
                    if all(str(n) in c for c in by_seed.values())
                }
                res[proc + "_seeds"] = len(by_seed)
            if "designed" in res:
                res["nominal"] = res["designed"].get(0)
            d = {r["seed"]: r["curve"] for r in rs if r["proc"] == "designed"}
            for other in ("random", "dopt"):
                b = {r["seed"]: r["curve"] for r in rs if r["proc"] == other}
                common = sorted(set(d) & set(b))
                if common:
                    res[f"designed_minus_{other}"] = {
                        n: _mean_ci(np.array([d[s][str(n)] - b[s][str(n)] for s in common]))
                        for n in range(1, BUDGET + 1)
                        if all(str(n) in d[s] and str(n) in b[s] for s in common)
                    }
            if "oracle" in res:
                target = 1.05 * res["oracle"][0]
                for proc in ("designed", "random", "optuna"):
                    if proc in res:
                        close = [n for n, v in res[proc].items() if n > 0 and v[0] <= target]
                        res[proc + "_first_within_5pct"] = min(close) if close else None
            summary[key] = res
    (out / "summary.json").write_text(json.dumps(summary, indent=2))

    def fmt(v: list[float] | None) -> str:
        return "-" if v is None else f"{v[0] * 1e4:.3f} [{v[1] * 1e4:.3f}, {v[2] * 1e4:.3f}]"

    lines.append(
        "| robot / task | (d) oracle | (e) nominal | (a) designed, 1 / 3 / 10 exp. | "
        "(b) random, 1 / 3 / 10 | (c) Optuna, 3 / 30 / 200 episodes | first n within 5 % of "
        "(d): a / b / c |"
    )
    lines.append("|---|---|---|---|---|---|---|")
    for key, res in summary.items():

        def at(proc: str, ns: tuple[int, ...], res: dict[str, Any] = res) -> str:
            c = res.get(proc, {})
            return " / ".join(f"{c[n][0] * 1e4:.3f}" if n in c else "-" for n in ns)

        firsts = " / ".join(
            str(res.get(f"{p}_first_within_5pct") or "none")
            for p in ("designed", "random", "optuna")
        )
        lines.append(
            f"| {key} | {fmt(res.get('oracle'))} | {fmt(res.get('nominal'))} | "
            f"{at('designed', (1, 3, 10))} | {at('random', (1, 3, 10))} | "
            f"{at('optuna', (3, 30, 200))} | {firsts} |"
        )
    lines.append("")
    lines.append("Costs x 1e4 (tracking_cost), medians over seeds [95 % bootstrap interval].")
    lines.append("")
    for other, title in (("random", "(b) random"), ("dopt", "D-optimal")):
        if not any(f"designed_minus_{other}" in r for r in summary.values()):
            continue
        lines.append(
            f"(a) - {title}, paired by seed, mean x 1e4 [95 % CI] at 1, 2, 3, 5, 10 experiments:"
        )
        lines.append("")
        for key, res in summary.items():
            dm = res.get(f"designed_minus_{other}", {})
            cells = ", ".join(
                f"{n}: {dm[n][0] * 1e4:+.3f} [{dm[n][1] * 1e4:+.3f}, {dm[n][2] * 1e4:+.3f}]"
                for n in (1, 2, 3, 5, 10)
                if n in dm
            )
            lines.append(f"- {key}: {cells}")
        lines.append("")
    above, mean_above, below = [], [], []
    for key, res in summary.items():
        for n, (m, lo, hi) in res.get("designed_minus_random", {}).items():
            where = f"{key} at {n}"
            if lo > 0:
                above.append(where)
            if m > 0:
                mean_above.append(f"{where} ({m * 1e4:+.4f})")
            if hi < 0:
                below.append(where)
    lines.append(
        f"Every count 1-{BUDGET}: (a) above (b) with an interval excluding 0: "
        f"{', '.join(above) or 'nowhere'}; mean of (a) - (b) above 0 (x 1e4): "
        f"{', '.join(mean_above) or 'nowhere'}; (a) below (b) with an interval excluding 0: "
        f"{', '.join(below) or 'nowhere'}."
    )
    (out / "table.md").write_text("\n".join(lines) + "\n")
    _figure(summary, out / "figure.png")
    return summary


def _figure(summary: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = list(summary)
    cols = 3
    rows = max(1, (len(keys) + cols - 1) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(15, 4.6 * rows), squeeze=False)
    styles = {
        "designed": ("C0", "o-", "(a) loop, designed"),
        "random": ("C1", "s--", "(b) loop, random tracks"),
        "dopt": ("C4", "d:", "loop, D-optimal"),
        "optuna": ("C2", "^-", "(c) Optuna on the plant"),
    }
    for i, key in enumerate(keys):
        ax = axes[i // cols][i % cols]
        res = summary[key]
        for proc, (color, fmt, label) in styles.items():
            c = res.get(proc)
            if not c:
                continue
            ns = sorted(n for n in c if n >= 1)
            m = np.array([c[n][0] for n in ns])
            lo = np.array([c[n][1] for n in ns])
            hi = np.array([c[n][2] for n in ns])
            ax.plot(ns, m, fmt, color=color, label=label, ms=4)
            ax.fill_between(ns, lo, hi, color=color, alpha=0.15)
        if "oracle" in res:
            ax.axhline(res["oracle"][0], color="k", lw=1, label="(d) oracle")
            ax.axhline(1.05 * res["oracle"][0], color="k", lw=0.8, ls=":", label="oracle + 5 %")
        if res.get("nominal"):
            ax.axhline(res["nominal"][0], color="C3", lw=1, ls="-.", label="(e) nominal model")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(key, fontsize=10)
        ax.set_xlabel("experiments (plant episodes) on the plant")
        ax.set_ylabel("true cost (median over seeds)")
        if i == 0:
            ax.legend(fontsize=7, loc="upper right")
    for j in range(len(keys), rows * cols):
        axes[j // cols][j % cols].axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def timing(repeats: int, out: Path) -> dict[str, Any]:
    """Wall time of the whole ``diffsim active --budget 3`` command (Python start-up, three
    rounds, outputs) on each hidden robot and the fixed task, robots alternated, medians."""
    import statistics
    import subprocess
    import tempfile

    from diffsim_env.bench import machine

    walls: dict[str, list[float]] = {r: [] for r in ROBOTS}
    for _ in range(repeats):
        for robot in ROBOTS:
            with tempfile.TemporaryDirectory() as d:
                t0 = time.perf_counter()
                r = subprocess.run(
                    [
                        sys.executable,
                        "-m",
                        "diffsim_env",
                        "active",
                        "--plant",
                        str(HERE / f"robot_{robot}.yaml"),
                        "--problem",
                        str(MODEL),
                        "--budget",
                        "3",
                        "--quiet",
                        "--output",
                        d,
                    ],
                    capture_output=True,
                    text=True,
                )
                walls[robot].append(time.perf_counter() - t0)
                if r.returncode != 0:
                    raise RuntimeError(r.stderr)
    res = {
        "machine": machine(),
        "repeats": repeats,
        "median_seconds": {r: statistics.median(w) for r, w in walls.items()},
        "all_seconds": walls,
    }
    (out / "timing.json").write_text(json.dumps(res, indent=2))
    for r, m in res["median_seconds"].items():
        print(f"diffsim active --budget 3, robot {r}: median {m:.1f} s of {repeats}")
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--true-seeds", type=int, default=200)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--robots", nargs="+", default=list(ROBOTS), choices=ROBOTS)
    ap.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    ap.add_argument(
        "--procs",
        nargs="+",
        default=["oracle", "designed", "random", "optuna"],
        choices=["oracle", "designed", "random", "dopt", "optuna"],
    )
    ap.add_argument("--output", default="results/bench_active")
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument("--timing", action="store_true", help="time the 3-round command only")
    ap.add_argument("--repeats", type=int, default=5, help="repeats of --timing")
    args = ap.parse_args()
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    if args.timing:
        timing(args.repeats, out)
        return 0
    runs_path = out / "runs.jsonl"
    runs = [json.loads(x) for x in runs_path.read_text().splitlines()] if runs_path.exists() else []
    if not args.report_only:
        from diffsim_env.bench import machine

        done = {(r["robot"], r["task"], r["proc"], r["seed"]) for r in runs}
        jobs = [
            {"robot": rb, "task": t, "proc": p, "seed": s, "true_seeds": args.true_seeds}
            for s in range(args.seeds)
            for p in args.procs
            for t in args.tasks
            for rb in args.robots
            if (rb, t, p, s) not in done
        ]
        if args.jobs > 1:
            # One core per run: the runs are the parallelism.
            os.environ["RAYON_NUM_THREADS"] = "1"
        print(f"{len(jobs)} runs to do ({len(done)} done) on {machine()}", file=sys.stderr)
        with ProcessPoolExecutor(max_workers=args.jobs) as ex, runs_path.open("a") as f:
            futs = [ex.submit(run_job, j) for j in jobs]
            for i, fu in enumerate(as_completed(futs)):
                r = fu.result()
                f.write(json.dumps(r) + "\n")
                f.flush()
                runs.append(json.loads(json.dumps(r)))
                print(
                    f"[{i + 1}/{len(jobs)}] {r['robot']}/{r['task']} {r['proc']} seed "
                    f"{r['seed']}: {r['wall']:.1f} s",
                    file=sys.stderr,
                )
        (out / "machine.json").write_text(json.dumps(machine(), indent=2))
    report(runs, out)
    print((out / "table.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

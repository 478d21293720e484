"""Control at its best, on equal terms: every controller's knobs and its filter's process noise
tuned by the same tuner with the same budget, then compared on held-out tasks, and the
crossover of the laws over the sensor noise.

    python scripts/bench_mpc.py tune      [--trials 150 --realizations 128]
    python scripts/bench_mpc.py validate  [--episodes 1000]          # seeds 5e9 ..
    python scripts/bench_mpc.py test      [--episodes 10000]         # seeds 14e9 .., once
    python scripts/bench_mpc.py crossover [--trials 60 --realizations 64 --episodes 500]

Every controller starts from its earlier tuning (``random_tracks_tuned``'s gains and filter; for
MPC, :data:`MPC_START`, the plain law's weights bundled before, on that filter) and is tuned by
CMA-ES (``diffsim_env.tune.fit(..., sampler="cmaes", filter=True)``) on the same training
seeds (``0 .. R-1``) for the same number of trials: each side gets ``trials x realizations``
episodes, no more. The tuned problems are written to ``--out/tuned/NAME.yaml``; ``validate``
and ``test`` read them. Validation seeds (5e9 ..) decide which variant is the best MPC;
``test`` evaluates the tuned problems once on fresh seeds (14e9 ..: the earlier results used
7e9, 8e9, 11e9 and 13e9 ..), paired per task against the stronger of the tuned laws, and the
shipped policies on the same tasks. ``crossover`` retunes every controller at each sensor-noise
scale (the estimator's noise, which here is the sensors' too, times the scale) with its own
smaller budget and evaluates it on validation seeds; the best policy (trained at the nominal
noise) is evaluated at each scale as it is.

Writes JSON and CSV under ``--out`` (default ``results/mpc``) and prints Markdown tables.
"""

from __future__ import annotations

import argparse
import copy
import json
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from diffsim_env import batch_rollout, load_problem
from diffsim_env.evaluate import paired, summarize
from diffsim_env.stats import mean_ci
from diffsim_env.tune import fit, training_seeds

ROOT = Path(__file__).resolve().parent.parent
VALIDATION_SEED0 = 5_000_000_000
TEST_SEED0 = 14_000_000_000
SCALES = (0.01, 0.03, 0.1, 0.3, 1.0, 2.0, 3.0)
#: The cascade's start: the wheel loops' kp_r, kp_l, ki_r, ki_l (the best of a hand sweep on
#: validation tasks, docs/controllers.md).
CASCADE_LOOP_GAINS = [0.2, 0.2, 0.01, 0.01]

#: The controllers: a bundled problem and the settings of its ``controller.mpc`` section.
CONTROLLERS: dict[str, tuple[str, dict[str, Any]]] = {
    "geometric": ("random_tracks_tuned", {}),
    # The geometric law's gains by its own strongest tuner, the gradient sampler (its filter as
    # bundled): the crossover's check that the black-box budget does not hold the law back.
    "geometric_gradient": ("random_tracks_tuned", {}),
    "mpc": ("random_tracks_mpc", {}),
    "mpc_cascaded": ("random_tracks_mpc", {"inner": "pi"}),
    "mpc_path": ("random_tracks_mpc", {"along": 1.0}),
    "mpc_terminal": ("random_tracks_mpc", {"terminal": "riccati"}),
    "mpc_long": ("random_tracks_mpc", {"horizon": 100, "block": 5, "terminal": "riccati"}),
    "mpc_cascaded_terminal": ("random_tracks_mpc", {"inner": "pi", "terminal": "riccati"}),
    "mpc_terminal_short": ("random_tracks_mpc", {"horizon": 10, "terminal": "riccati"}),
    "mpc_cascaded_path": ("random_tracks_mpc", {"inner": "pi", "along": 1.0}),
    "mpc_cascaded_long": (
        "random_tracks_mpc",
        {"inner": "pi", "horizon": 100, "block": 5, "terminal": "riccati"},
    ),
}


def machine() -> dict[str, Any]:
    """What the benchmark ran on (:func:`diffsim_env.bench.machine`) and the commit."""
    from diffsim_env.bench import machine as what

    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
    ).stdout.strip()
    return {**what(), "commit": commit}


#: Where every MPC starts: the plain law's weights as they were bundled before this benchmark
#: (``random_tracks_mpc`` until 2026-12-22), on ``random_tracks_tuned``'s filter and fallback.
MPC_START = {
    "horizon": 20,
    "position": 7.063669490281034,
    "heading": 1.0,
    "effort": 0.23114341189704704,
    "rate": 0.0010000000000000002,
}


def problem_dict(name: str, scale: float = 1.0) -> dict[str, Any]:
    """The controller's problem, at its start, as a dict, its sensor noise times ``scale``."""
    base, mpc = CONTROLLERS[name]
    d = copy.deepcopy(load_problem(base).to_dict())
    if base == "random_tracks_mpc":
        d = copy.deepcopy(load_problem("random_tracks_tuned").to_dict())
        d["controller"]["type"] = "mpc"
        d["controller"]["mpc"] = {**MPC_START, **mpc}
    if "along" in mpc:  # from the isotropic cost
        d["controller"]["mpc"]["along"] = d["controller"]["mpc"]["position"]
    if mpc.get("inner") == "pi":  # low loop gains (the fallback's 3.8 make the cascade ring)
        d["controller"]["gains"][3:] = CASCADE_LOOP_GAINS
    if scale != 1.0:
        for f in ("noise_pos", "noise_angle", "enc_angle_noise"):
            d["estimator"][f] *= scale
    return d


def tuned_path(out: Path, name: str, scale: float = 1.0) -> Path:
    tag = "" if scale == 1.0 else f"_x{scale:g}"
    return out / "tuned" / f"{name}{tag}.yaml"


def tune_one(name: str, scale: float, trials: int, realizations: int, out: Path) -> dict:
    p = load_problem(problem_dict(name, scale))
    t0 = time.perf_counter()
    gradient = name.endswith("_gradient")
    res = fit(
        p,
        training_seeds(0, realizations),
        sampler="gradient" if gradient else "cmaes",
        trials=trials,
        seed=0,
        filter=not gradient,
    )
    tuned = p.with_knobs(res["values"], filter=not gradient)
    path = tuned_path(out, name, scale)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(
        f"# {name} at {scale:g}x the sensor noise, tuned by scripts/bench_mpc.py (CMA-ES, "
        f"{trials} trials x {realizations} realizations, the filter's process noise too).\n"
        + tuned.to_yaml()
    )
    return {
        "name": name,
        "scale": scale,
        "names": res["names"],
        "values": res["values"],
        "start_cost": res["start_cost"],
        "training_cost": res["cost"],
        "episodes": trials * realizations,
        "wall_seconds": time.perf_counter() - t0,
        "file": str(path),
    }


def run(problems: dict[str, Any], seeds: np.ndarray) -> dict[str, dict[str, np.ndarray]]:
    """Every problem as it is on ``seeds``: per name, the metric arrays."""
    return {
        n: {k: v[0] for k, v in batch_rollout(p, None, seeds).items()} for n, p in problems.items()
    }


def row(name: str, m: dict[str, np.ndarray], ref: dict[str, np.ndarray] | None) -> dict:
    s = summarize(m)
    if ref is not None and ref is not m:
        s["difference"] = paired(m["tracking_cost"], ref["tracking_cost"])
    return s


def table(rows: dict[str, dict], ref: str) -> str:
    out = [
        f"| controller | mean tracking_cost [95% CI] | median | worst 1% share | vs {ref}: "
        "mean [95% CI], median, wins | fallback ticks |",
        "|---|---|---|---|---|---|",
    ]
    for n, s in rows.items():
        c = s["tracking_cost"]
        d = None if n == ref else s.get("difference")
        base = rows[ref]["tracking_cost"]["mean"]
        if d is None:
            vs = "-"
        else:
            lo, hi = (100 * v / base for v in d["tracking_cost_policy_minus_default"]["ci95"])
            vs = (
                f"{100 * d['relative_change']:+.1f}% [{lo:+.1f}, {hi:+.1f}], "
                f"{100 * d['median_relative_change']:+.1f}%, "
                f"{100 * d['policy_better_fraction']:.0f}%"
            )
        out.append(
            f"| {n} | {c['mean']:.6f} [{c['ci95'][0]:.6f}, {c['ci95'][1]:.6f}] | "
            f"{s['median_tracking_cost']:.6f} | {100 * s['worst_1pct_share']:.1f}% | {vs} | "
            f"{s['mpc_fallbacks']} |"
        )
    return "\n".join(out)


def evaluate_tuned(out: Path, names: list[str], seeds: np.ndarray, shipped: bool) -> dict:
    problems = {n: load_problem(tuned_path(out, n)) for n in names}
    if shipped:  # the bundled tuned and given gains as they are
        problems |= {
            f"{b} (shipped)": load_problem(b) for b in ("random_tracks_tuned", "random_tracks")
        }
    res = run(problems, seeds)
    classical = [n for n in res if not n.startswith("mpc")]
    geo = min(classical, key=lambda n: res[n]["tracking_cost"].mean())
    rows = {n: row(n, m, res[geo]) for n, m in res.items()}
    return {"reference": geo, "rows": rows, "seeds": [int(seeds[0]), int(seeds[-1])], "runs": res}


def cmd_tune(a: argparse.Namespace) -> None:
    out = Path(a.out)
    results = []
    for n in a.only or CONTROLLERS:
        r = tune_one(n, 1.0, a.trials, a.realizations, out)
        print(
            f"{n}: {r['start_cost']:.6g} -> {r['training_cost']:.6g} ({r['wall_seconds']:.0f} s)",
            flush=True,
        )
        results.append(r)
    path = out / "tune.json"
    old = json.loads(path.read_text()) if path.exists() and a.only else {"runs": []}
    kept = [r for r in old["runs"] if r["name"] not in {x["name"] for x in results}]
    path.write_text(json.dumps({"machine": machine(), "runs": kept + results}, indent=1))


def policy_rows(names: list[str], seeds: np.ndarray, ref: dict[str, np.ndarray]) -> dict:
    """Each shipped policy on the tasks of ``seeds`` (its first episode of each), paired with
    the reference controller on the same tasks (a task where the policy collided and the
    reference did not counts as lost)."""
    from diffsim_env.evaluate import load_policy, load_run, policy_env, run_policy

    rows = {}
    for name in names:
        path, cfg = load_run(name)
        kw = dict(cfg.get("env_kwargs") or {})
        venv = policy_env(cfg["env_id"], kw, len(seeds), int(seeds[0]))
        m = run_policy(load_policy(path, cfg), len(seeds), int(seeds[0]), venv)
        venv.close()
        s = summarize(m)
        lost = (m["collided"] > 0) & ~(ref["collided"] > 0)
        s["difference"] = paired(m["tracking_cost"], ref["tracking_cost"], lost)
        s["acts_on"] = kw.get("problem", "empty")
        rows[name] = s
        print(f"{name}: {s['tracking_cost']['mean']:.6g}", flush=True)
    return rows


def cmd_evaluate(a: argparse.Namespace, seed0: int, tag: str) -> None:
    out = Path(a.out)
    names = [n for n in (a.only or CONTROLLERS) if tuned_path(out, n).exists()]
    seeds = np.arange(seed0, seed0 + a.episodes, dtype=np.uint64)
    t0 = time.perf_counter()
    res = evaluate_tuned(out, names, seeds, shipped=True)
    runs = res.pop("runs")
    if a.policies:
        # Against the stronger of the classical controllers: the tuned law or the best MPC.
        best = min(res["rows"], key=lambda n: res["rows"][n]["tracking_cost"]["mean"])
        res["strongest"] = best
        res["policies"] = policy_rows(a.policies, seeds, runs[best])
    res["machine"] = machine()
    res["wall_seconds"] = time.perf_counter() - t0
    (out / f"{tag}.json").write_text(json.dumps(res, indent=1))
    print(
        f"{a.episodes} tasks of random_tracks, seeds {seed0} ..; differences against the "
        f"stronger classical law, {res['reference']}, paired per task\n"
    )
    print(table(res["rows"], res["reference"]))
    if a.policies:
        best = res["strongest"]
        print(f"\nThe shipped policies against the strongest classical controller, {best}:\n")
        print(table({best: res["rows"][best], **res["policies"]}, best))


def cmd_crossover(a: argparse.Namespace) -> None:
    out = Path(a.out)
    names = a.only or ["geometric", "mpc", "mpc_cascaded", "mpc_cascaded_path"]
    seeds = np.arange(VALIDATION_SEED0, VALIDATION_SEED0 + a.episodes, dtype=np.uint64)
    rows = []
    for s in a.scales:
        for n in names:
            r = tune_one(n, s, a.trials, a.realizations, out / "crossover")
            m = batch_rollout(load_problem(r["file"]), None, seeds)["tracking_cost"][0]
            mean, lo, hi = mean_ci(m)
            rows.append({"scale": s, "controller": n, "mean": mean, "lo": lo, "hi": hi})
            print(f"x{s:g} {n}: {mean:.6g} [{lo:.6g}, {hi:.6g}]", flush=True)
        if a.policy:
            rows.append({"scale": s, "controller": a.policy, **policy_at(a.policy, s, seeds)})
            print(f"x{s:g} {a.policy}: {rows[-1]['mean']:.6g}", flush=True)
    # Rows of other controllers from an earlier run are kept (``--only`` adds or redoes some).
    earlier = out / "crossover.json"
    if earlier.exists():
        redone = {r["controller"] for r in rows}
        kept = [r for r in json.loads(earlier.read_text())["rows"] if r["controller"] not in redone]
        rows = kept + rows
    with open(out / "crossover.csv", "w") as f:
        f.write("scale,controller,mean_tracking_cost,ci95_low,ci95_high\n")
        for r in rows:
            f.write(
                f"{r['scale']:g},{r['controller']},{r['mean']:.9g},{r['lo']:.9g},{r['hi']:.9g}\n"
            )
    (out / "crossover.json").write_text(
        json.dumps(
            {
                "machine": machine(),
                "trials": a.trials,
                "realizations": a.realizations,
                "episodes": a.episodes,
                "rows": rows,
            },
            indent=1,
        )
    )
    plot_crossover(rows, out / "crossover.png")


def policy_at(model: str, scale: float, seeds: np.ndarray) -> dict[str, float]:
    """A shipped policy, trained at the nominal noise, on its problem at ``scale`` x the noise."""
    from diffsim_env.evaluate import load_policy, load_run, policy_env, run_policy

    path, cfg = load_run(model)
    kw = dict(cfg.get("env_kwargs") or {})
    d = load_problem(kw.get("problem", "empty")).to_dict()
    for f in ("noise_pos", "noise_angle", "enc_angle_noise"):
        d["estimator"][f] *= scale
    with tempfile.TemporaryDirectory() as tmp:
        prob = Path(tmp) / "scaled.yaml"
        prob.write_text(load_problem(d).to_yaml())
        kw["problem"] = str(prob)
        venv = policy_env(cfg["env_id"], kw, len(seeds), int(seeds[0]))
        agent = load_policy(path, {**cfg, "env_kwargs": kw})
        cost = run_policy(agent, len(seeds), int(seeds[0]), venv)["tracking_cost"]
    mean, lo, hi = mean_ci(cost)
    return {"mean": mean, "lo": lo, "hi": hi}


def plot_crossover(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for n in dict.fromkeys(r["controller"] for r in rows):
        rs = [r for r in rows if r["controller"] == n]
        x = [r["scale"] for r in rs]
        ax.errorbar(
            x,
            [r["mean"] for r in rs],
            yerr=[[r["mean"] - r["lo"] for r in rs], [r["hi"] - r["mean"] for r in rs]],
            marker="o",
            capsize=3,
            label=n,
        )
    ax.set(
        xscale="log",
        yscale="log",
        xlabel="sensor noise (x the bundled noise)",
        ylabel="mean tracking_cost (validation tasks)",
    )
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("stage", choices=["tune", "validate", "test", "crossover"])
    ap.add_argument("--trials", type=int, default=150)
    ap.add_argument("--realizations", type=int, default=128)
    ap.add_argument("--episodes", type=int, default=None)
    ap.add_argument("--only", nargs="*", choices=list(CONTROLLERS))
    ap.add_argument("--scales", nargs="*", type=float, default=list(SCALES))
    ap.add_argument("--policy", default=None, help="crossover: a shipped policy to add")
    ap.add_argument("--policies", nargs="*", default=None, help="validate/test: shipped policies")
    ap.add_argument("--out", default="results/mpc")
    a = ap.parse_args()
    Path(a.out).mkdir(parents=True, exist_ok=True)
    if a.stage == "tune":
        cmd_tune(a)
    elif a.stage == "validate":
        a.episodes = a.episodes or 1000
        cmd_evaluate(a, VALIDATION_SEED0, "validate")
    elif a.stage == "test":
        a.episodes = a.episodes or 10_000
        cmd_evaluate(a, TEST_SEED0, "test")
    else:
        a.episodes = a.episodes or 500
        cmd_crossover(a)


if __name__ == "__main__":
    main()

"""Benchmarks of derivatives, identification, identify-then-tune and experiment design.

Run: ``.venv/bin/python scripts/bench_identify.py [--quick]``; prints tables and writes
results/bench_identify.json. Every comparison is measured in the same run; times are medians.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import diffsim_env as de
from diffsim_env import design
from diffsim_env.bench import machine as bench_machine
from diffsim_env.cli import write_log_csv
from diffsim_env.identify import identified_problem, identify
from diffsim_env.sensitivity import PARAMETERS

ROOT = Path(__file__).resolve().parent.parent
KEYS = ("robot.wheel_radius", "robot.base_diameter", "robot.time_constant", "robot.slip")


def variant(base: str, robot: dict, estimator: dict | None = None) -> de.Problem:
    d = de.load_problem(base).to_dict()
    d["robot"].update(robot)
    d["estimator"].update(estimator or {})
    return de.Problem.from_dict(d)


def log_of(problem, seed: int, gains=None) -> dict:
    sim = de.Simulator(problem, seed=seed)
    if gains is not None:
        sim.set_gains(gains)
    sim.run()
    return sim.log()


def truth_of(problem) -> list[float]:
    r = problem.to_dict()["robot"]
    return [r["wheel_radius"], r["base_diameter"], r["time_constant"], r["slip_r"]]


def ci(x: np.ndarray) -> tuple[float, float, float]:
    m = float(np.mean(x))
    h = 1.96 * float(np.std(x, ddof=1)) / np.sqrt(len(x))
    return m, m - h, m + h


def accuracy(name: str, problem, n: int, first_seed: int, logs_per_fit: int = 1) -> dict:
    """Identification over n experiments: errors, coverage, efficiency against the CRB."""
    truth = np.array(truth_of(problem))
    crb = np.array(design.rank(problem, [problem, problem], realizations=16)["rel_std"][0])
    vals, stds, cover, rcover, times, iters = [], [], [], [], [], []
    for i in range(n):
        seeds = [first_seed + logs_per_fit * i + j for j in range(logs_per_fit)]
        logs = [log_of(problem, s) for s in seeds]
        t0 = time.perf_counter()
        res = identify(problem, logs)
        times.append(time.perf_counter() - t0)
        iters.append(res["iterations"])
        v = np.array(res["values"])
        s = np.array([np.inf if x is None else x for x in res["std"]])
        vals.append(v)
        stds.append(s)
        cover.append(np.abs(v - truth) <= 1.96 * s)
        rs = np.array([np.inf if x is None else x for x in res["robust_std"]])
        rcover.append(np.abs(v - truth) <= 1.96 * rs)
    vals, stds, cover = np.array(vals), np.array(stds), np.array(cover)
    rel = np.abs(vals - truth) / truth
    out = {
        "setup": name,
        "truth": dict(zip(KEYS, truth.tolist(), strict=True)),
        "experiments": n,
        "logs_per_fit": logs_per_fit,
        "median_abs_rel_error": dict(zip(KEYS, np.median(rel, axis=0).tolist(), strict=True)),
        "coverage95": dict(zip(KEYS, cover.mean(axis=0).tolist(), strict=True)),
        "coverage95_robust": dict(zip(KEYS, np.mean(rcover, axis=0).tolist(), strict=True)),
        "empirical_rel_std": dict(
            zip(KEYS, (np.std(vals, axis=0, ddof=1) / truth).tolist(), strict=True)
        ),
        "reported_rel_std_mean": dict(
            zip(KEYS, (np.mean(stds, axis=0) / truth).tolist(), strict=True)
        ),
        "crb_rel_std_at_truth": dict(zip(KEYS, (crb / logs_per_fit**0.5).tolist(), strict=True)),
        "fit_seconds_median": float(np.median(times)),
        "iterations": [int(np.min(iters)), int(np.median(iters)), int(np.max(iters))],
    }
    return out


def cli_seconds(problem_name: str, repeats: int) -> float:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "exp.csv"
        write_log_csv(p, log_of(problem_name, 1))
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            subprocess.run(
                [
                    sys.executable,
                    "-m",
                    "diffsim_env",
                    "identify",
                    str(p),
                    "--problem",
                    problem_name,
                    "--output",
                    str(Path(d) / "out"),
                    "--quiet",
                ],
                check=True,
            )
            ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def gradient_cost(repeats: int) -> dict:
    """Gradient of a 16-realization batch mean w.r.t. 10 parameters against the plain batch."""
    params = list(PARAMETERS[:10])  # the seven gains, r, L, tau
    p = de.load_problem("peer_default")
    seeds = np.arange(16, dtype=np.uint64)
    g = np.array([p.gains])
    t_plain, t_grad = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        de.batch_rollout(p, g, seeds)
        t_plain.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        out = de.sensitivities(p, params, seeds)
        t_grad.append(time.perf_counter() - t0)
    grad = out["metrics_jac"][:, 0, :].mean(axis=0)
    return {
        "ticks_per_episode": p.n_ticks,
        "plain_batch_ms": 1e3 * float(np.median(t_plain)),
        "value_and_gradient_ms": 1e3 * float(np.median(t_grad)),
        "ratio": float(np.median(t_grad) / np.median(t_plain)),
        "peer_ms_per_adam_step": [42, 64],
        "gradient_norm": float(np.linalg.norm(grad)),
    }


def identify_then_tune(heldout: int, trials: int, repeats: int) -> dict:
    """(a) given gains, (b) tuned on the nominal model, (a') given gains on the identified
    model, (c) identified then tuned; all deployed on the hidden robot and scored on the same
    fresh seeds. Repeated with other experiment and tuner seeds: each repeat is a new
    identification experiment and new tuning runs."""
    from diffsim_env import tune

    hidden = de.load_problem("peer_default")
    hd = hidden.to_dict()
    nominal = variant(
        "peer_default",
        {
            "wheel_radius": hd["estimator"]["wheel_radius"],
            "base_diameter": hd["estimator"]["base_diameter"],
        },
    )
    seeds = np.arange(9_000_000, 9_000_000 + heldout, dtype=np.uint64)
    given = de.batch_rollout(hidden, np.array([hidden.gains]), seeds)["tracking_cost"][0]
    runs = []
    for rep in range(repeats):
        t0 = time.perf_counter()
        res = identify(hidden, [log_of(hidden, 1 + rep)])
        ident = identified_problem(hidden, res)
        t_id = time.perf_counter() - t0
        tuned, tune_seconds = {}, {}
        with tempfile.TemporaryDirectory() as d:
            for key, problem in (("b", nominal), ("c", ident)):
                t0 = time.perf_counter()
                tuned[key] = tune.tune(
                    problem,
                    trials=trials,
                    seed=rep,
                    output=Path(d) / key,
                    heldout_seeds=2,
                    progress=False,
                )["tuned_gains"]
                tune_seconds[key] = time.perf_counter() - t0
        gb, gc = tuned["b"], tuned["c"]
        # Deployed: the hidden robot, with the estimator's model each controller believes.
        deploy_c = variant(
            "peer_default", {}, {"wheel_radius": res["model"][0], "base_diameter": res["model"][1]}
        )
        cost = {
            "a_given": given,
            "b_tuned_on_nominal": de.batch_rollout(hidden, np.array([gb]), seeds)["tracking_cost"][
                0
            ],
            "a2_given_gains_identified_model": de.batch_rollout(
                deploy_c, np.array([hidden.gains]), seeds
            )["tracking_cost"][0],
            "c_identified_then_tuned": de.batch_rollout(deploy_c, np.array([gc]), seeds)[
                "tracking_cost"
            ][0],
        }
        run = {
            "experiment_seed": 1 + rep,
            "tuner_seed": rep,
            "identify_seconds": t_id,
            "tune_seconds": tune_seconds,
            "gains": tuned,
            "identified": dict(zip(res["params"], res["values"], strict=True)),
            "mean_tracking_cost": {k: float(v.mean()) for k, v in cost.items()},
        }
        for other in ("a_given", "b_tuned_on_nominal", "a2_given_gains_identified_model"):
            m, lo, hi = ci(cost["c_identified_then_tuned"] - cost[other])
            run[f"c_minus_{other}"] = {
                "mean": m,
                "ci95": [lo, hi],
                "wins": float(np.mean(cost["c_identified_then_tuned"] < cost[other])),
            }
        runs.append(run)
    return {"heldout_seeds": heldout, "trials": trials, "runs": runs}


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    ra = np.argsort(np.argsort(a))
    rb = np.argsort(np.argsort(b))
    return float(np.corrcoef(ra, rb)[0, 1])


def design_benchmark(candidates: int, repeats: int) -> dict:
    """The loop as a user runs it: a pilot experiment on a hidden robot, identification, then
    `design` of N random tracks with the identified robot as the belief; each candidate is
    then run `repeats` times on the hidden robot and L identified from each run."""
    hidden_robot = {
        "wheel_radius": 0.0158,
        "base_diameter": 0.094,
        "time_constant": 0.07,
        "slip_r": 0.1,
        "slip_l": 0.1,
    }
    hidden = variant("random_tracks", hidden_robot)
    pilot = design.rank(hidden, 2, seed=999_000, realizations=1)["candidates"][0]
    res = identify(pilot, [log_of(pilot, 4242)])
    belief = hidden.to_dict()
    r0, l0, tau0, s0, s1 = res["model"]
    belief["robot"].update(
        wheel_radius=r0, base_diameter=l0, time_constant=tau0, slip_r=s0, slip_l=s1
    )
    belief["estimator"].update(wheel_radius=r0, base_diameter=l0)
    t0 = time.perf_counter()
    r = design.rank(de.Problem.from_dict(belief), candidates, seed=0, realizations=4)
    t_design = time.perf_counter() - t0
    L = hidden_robot["base_diameter"]
    err = np.zeros((candidates, repeats))
    for i, cand in enumerate(r["candidates"]):
        d = cand.to_dict()
        d["robot"].update(hidden_robot)  # the experiment runs on the hidden robot
        real = de.Problem.from_dict(d)
        for s in range(repeats):
            fit = identify(cand, [log_of(real, 500_000 + 1000 * i + s)])
            err[i, s] = abs(fit["values"][1] - L) / L
    scores = np.asarray(r["scores"])
    order = r["order"]
    picks = {"best": order[0], "median": order[len(order) // 2], "worst": order[-1]}
    out = {
        "candidates": candidates,
        "repeats": repeats,
        "pilot_identified": dict(zip(res["params"], res["values"], strict=True)),
        "design_seconds": t_design,
        "spearman_score_vs_mean_error_L": spearman(scores, err.mean(axis=1)),
        "share_of_tracks_with_larger_mean_error_than_best": float(
            np.mean(err.mean(axis=1) > err[order[0]].mean())
        ),
        "picks": {},
    }
    for label, i in picks.items():
        out["picks"][label] = {
            "candidate": r["labels"][i],
            "score": r["scores"][i],
            "crb_rel_std_L": r["rel_std"][i][1],
            "median_abs_rel_error_L": float(np.median(err[i])),
            "mean_abs_rel_error_L": float(np.mean(err[i])),
        }
    m, lo, hi = ci(err[order[0]] - err[picks["median"]])
    out["best_minus_median_mean_error_L"] = {"mean": m, "ci95": [lo, hi]}
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--output", default="results/bench_identify.json")
    a = ap.parse_args()
    n = 20 if a.quick else 200
    report = {
        "machine": bench_machine(),
        "python": sys.version.split()[0],
    }
    t = time.perf_counter()
    report["accuracy"] = [
        accuracy("peer_default", de.load_problem("peer_default"), n, 100_000),
        accuracy("peer_default, 2 logs", de.load_problem("peer_default"), n // 2, 200_000, 2),
        accuracy(
            "hidden A (feasible: r 0.016, L 0.089, tau 0.05, slip 0.1)",
            de.load_problem("feasible"),
            n,
            300_000,
        ),
        accuracy(
            "hidden B (r 0.021, L 0.12, tau 0.03, slip 0.05; model r 0.02, L 0.1)",
            variant(
                "peer_default",
                {
                    "wheel_radius": 0.021,
                    "base_diameter": 0.12,
                    "time_constant": 0.03,
                    "slip_r": 0.05,
                    "slip_l": 0.05,
                },
                {"wheel_radius": 0.02, "base_diameter": 0.1},
            ),
            n,
            400_000,
        ),
    ]
    report["cli_identify_seconds"] = cli_seconds("peer_default", 3 if a.quick else 7)
    report["gradient"] = gradient_cost(5 if a.quick else 25)
    report["identify_then_tune"] = identify_then_tune(
        200 if a.quick else 1000, 20 if a.quick else 100, 1 if a.quick else 3
    )
    report["design"] = design_benchmark(50, 4 if a.quick else 20)
    report["wall_seconds"] = time.perf_counter() - t
    Path(a.output).parent.mkdir(parents=True, exist_ok=True)
    Path(a.output).write_text(json.dumps(report, indent=2))
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()

"""The active loop (``diffsim active``) on robots of another structure than the nominal model's.

Where diffsim's grown model covers the structure (an actuation delay, a second-order motor),
the plant is diffsim's robot with that structure (the stand-in's equal: tests/test_standin.py
and tests/test_motor2.py), so the deployed controller's true cost is measured on it, against
the oracle (gains tuned on the true robot, with its structure, at 3x the loop's tuning budget
on 4x its realizations) and against tuning on the nominal model (round 0). Where it does not
(a deadzone, a late pose, unequal wheels), the plant is the stand-in robot
(``diffsim_env/plants/standin.py``) and the loop must stop before deploying, naming the
failed tests.

Run: ``.venv/bin/python scripts/bench_active_structures.py [--seeds N] [--budget B]``; prints
the table and writes ``docs/assets/bench_active_structures.json``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import diffsim_env as de
from diffsim_env.active import (
    TRUE_SEED0,
    MismatchError,
    SimulatedPlant,
    UnidentifiedError,
    active_tune,
    task_on,
)
from diffsim_env.bench import machine as bench_machine
from diffsim_env.plants.example import drive
from diffsim_env.tune import fit, training_seeds
from diffsim_env.vector import batch_rollout

ROOT = Path(__file__).resolve().parent.parent
HERE = ROOT / "scripts" / "bench_active"
MODEL = HERE / "model.yaml"
ROBOT = HERE / "robot_dynamics.yaml"
ORACLE_TRIALS, ORACLE_REALIZATIONS = 120, 64

#: name: (robot fields of diffsim's grown model, or None; the stand-in's settings, or None).
STRUCTURES = {
    "the model's own structure": ({}, None),
    "delay 40 ms": ({"delay_ticks": 4}, None),
    "second-order motor, damping 0.4": ({"motor_damping": 0.4}, None),
    "deadzone 8 %": (None, {"deadzone": 0.08}),
    "pose 40 ms late": (None, {"pose_latency_ms": 40}),
    "unequal wheels 4 %": (None, {"wheel_scale": (1.02, 0.98)}),
}


def true_cost(plant: SimulatedPlant, belief, gains, seeds) -> float:
    deployed = plant.on(task_on(de.load_problem(MODEL), belief, gains))
    return float(batch_rollout(deployed, None, seeds, threads=1)["tracking_cost"][0].mean())


def covered(name: str, fields: dict, seeds: list[int], budget: int, tmp: Path, n_true: int):
    d = de.load_problem(ROBOT).to_dict()
    d["robot"].update(fields)
    path = tmp / "plant.yaml"
    path.write_text(de.load_problem(d).to_yaml())
    plant = SimulatedPlant(path)
    true_seeds = np.arange(n_true, dtype=np.uint64) + np.uint64(TRUE_SEED0)
    runs = []
    for s in seeds:
        t0 = time.perf_counter()
        try:
            summ = active_tune(
                plant, MODEL, budget=budget, seed=s, output=None, pdf=False, true_seeds=n_true
            )
        except UnidentifiedError as e:  # a MismatchError too: a miss of the loop, said
            runs.append({"seed": s, "refused": str(e)})
            continue
        belief = plant.true_model()
        res = fit(
            task_on(de.load_problem(MODEL), belief),
            training_seeds(s, ORACLE_REALIZATIONS),
            trials=ORACLE_TRIALS,
            seed=s,
        )
        oracle = true_cost(plant, belief, res["values"], true_seeds)
        rounds = summ["rounds"]
        runs.append(
            {
                "seed": s,
                "oracle": oracle,
                "costs": [r["true_cost"]["mean"] for r in rounds],
                "check": [r.get("model_check", {}).get("model_fits") for r in rounds],
                "delay": [
                    (r["estimates"] or {}).get("robot.delay_ticks", {}).get("value") for r in rounds
                ],
                "wall_seconds": time.perf_counter() - t0,
            }
        )
    return {"structure": name, "covered": True, "runs": runs}


def uncovered(name: str, settings: dict, seeds: list[int], budget: int, tmp: Path):
    runs = []
    for s in seeds:

        def plant(experiment: Path, s=s) -> Path:
            log = tmp / f"{Path(experiment).stem}_robot.csv"
            with contextlib.redirect_stdout(io.StringIO()):
                drive(experiment, log, robot=ROBOT, seed=s, **settings)
            return log

        out = tmp / f"run_{name.split()[0]}_{s}"
        try:
            summ = active_tune(plant, MODEL, budget=budget, seed=s, output=out, pdf=False)
            runs.append({"seed": s, "refused": None, "deployed_rounds": len(summ["rounds"]) - 1})
        except MismatchError:
            summ = json.loads((out / "summary.json").read_text())
            mc = summ["refused"]["model_check"]
            runs.append(
                {
                    "seed": s,
                    "refused": summ["refused"]["round"],
                    "failed": [n for n, t in mc["tests"].items() if not t["pass"]],
                    "warning": mc["warning"],
                }
            )
        except UnidentifiedError as e:
            summ = json.loads((out / "summary.json").read_text())
            mc = summ["refused"]["model_check"]
            runs.append(
                {
                    "seed": s,
                    "refused": summ["refused"]["round"],
                    "unidentified": summ["refused"]["parameters"],
                    "failed": [n for n, t in mc["tests"].items() if not t["pass"]],
                    "why": str(e),
                }
            )
    return {"structure": name, "covered": False, "runs": runs}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--budget", type=int, default=3)
    ap.add_argument("--true-seeds", type=int, default=200)
    ap.add_argument("--only", nargs="*")
    ap.add_argument("--out", default=str(ROOT / "docs" / "assets" / "bench_active_structures.json"))
    a = ap.parse_args()
    seeds = list(range(a.seeds))
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for name, (fields, settings) in STRUCTURES.items():
            if a.only and not any(o in name for o in a.only):
                continue
            t0 = time.perf_counter()
            if fields is not None:
                row = covered(name, fields, seeds, a.budget, Path(d), a.true_seeds)
                for r in row["runs"]:
                    if "refused" in r:
                        print(f"{name:<34} seed {r['seed']}: REFUSED: {r['refused']}", flush=True)
                        continue
                    rel = [c / r["oracle"] - 1 for c in r["costs"]]
                    print(
                        f"{name:<34} seed {r['seed']}: vs oracle by round "
                        + " ".join(f"{100 * x:+.1f}%" for x in rel)
                        + f"; check {r['check'][1:]}; delay {r['delay'][1:]}",
                        flush=True,
                    )
            else:
                row = uncovered(name, settings, seeds, a.budget, Path(d))
                for r in row["runs"]:
                    print(
                        f"{name:<34} seed {r['seed']}: refused at round {r['refused']}: "
                        f"{r.get('failed', r.get('why'))}",
                        flush=True,
                    )
            row["wall_seconds"] = time.perf_counter() - t0
            rows.append(row)
    out = {
        "machine": bench_machine(),
        "command": "python scripts/bench_active_structures.py " + " ".join(sys.argv[1:]),
        "model": str(MODEL.relative_to(ROOT)),
        "robot": str(ROBOT.relative_to(ROOT)),
        "structures": rows,
    }
    Path(a.out).write_text(json.dumps(out, indent=1))
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()

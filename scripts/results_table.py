"""The README's results table: every shipped policy against the given (untuned) and the tuned
static gains on the same held-out tasks, with `diffsim evaluate`.

    python scripts/results_table.py [--episodes 10000] [--seed 13000000000] [--out-dir results/models]

Training episodes draw their seeds from splitmix64 of 0 .. num_envs - 1, the learning curves
use 3e9 .., the tuner trained on 0 .. 127 and 1e6 .. 1e6 + 255, earlier results used 7e9 ..,
8e9 .. and 11e9 ..: the default seeds here (13e9 ..) are far from all of them.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from diffsim_env.evaluate import (
    EVAL_EPISODES,
    EVAL_SEED0,
    baseline_controller,
    evaluate,
    paired,
    run_static,
    summarize,
)
from diffsim_env.problem import bundled_models, load_problem

GIVEN, TUNED, MPC = "random_tracks", "random_tracks_tuned", "random_tracks_mpc"


def against(res: dict[str, Any], name: str) -> dict[str, Any]:
    """The policy's paired comparison with the static controller of problem ``name``."""
    if Path(res["problem"]).stem == name:
        return {**res["default"], "difference": res["difference"]}
    return res["baselines"][name]


def cell(d: dict[str, Any]) -> str:
    diff = d["difference"]
    m = diff["tracking_cost_policy_minus_default"]
    base = d["tracking_cost"]["mean"]
    lo, hi = (100 * v / base for v in m["ci95"])
    return (
        f"{100 * diff['relative_change']:+.1f}% [{lo:+.1f}, {hi:+.1f}], median "
        f"{100 * diff['median_relative_change']:+.1f}%, wins "
        f"{100 * diff['policy_better_fraction']:.0f}%"
    )


def cost(d: dict[str, Any]) -> str:
    """Mean cost and the share of it held by the worst 1% of tasks."""
    return f"{d['tracking_cost']['mean']:.6f} ({100 * d['worst_1pct_share']:.1f}%)"


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--episodes", type=int, default=EVAL_EPISODES)
    p.add_argument("--seed", type=int, default=EVAL_SEED0)
    p.add_argument("--out-dir", default="results/models")
    a = p.parse_args()
    rows, out = [], {}
    # The static controllers among themselves: MPC against the given and the tuned gains.
    seeds = np.arange(a.seed, a.seed + a.episodes, dtype=np.uint64)
    base = load_problem(GIVEN)
    runs = run_static(base, {n: baseline_controller(n) for n in (GIVEN, TUNED, MPC)}, seeds)
    print(f"MPC ({MPC}) against the static gains on the same {a.episodes} tasks:\n")
    print("| controller | mean tracking_cost (worst 1% share) | MPC vs it |")
    print("|---|---|---|")
    out["static"] = {}
    for n in (GIVEN, TUNED, MPC):
        d = summarize(runs[n])
        if n != MPC:
            d["difference"] = paired(runs[MPC]["tracking_cost"], runs[n]["tracking_cost"])
        out["static"][n] = d
        print(f"| {n} | {cost(d)} | {cell(d) if n != MPC else '-'} |")
    print(f"\nMPC fallbacks: {int(runs[MPC]['mpc_fallbacks'].sum())} ticks in all\n")
    for name in bundled_models():
        res = evaluate(
            name,
            episodes=a.episodes,
            seed=a.seed,
            out_dir=a.out_dir,
            name=name,
            replay_episode=False,
        )
        out[name] = res
        t = res["trained"]
        g, tu, mp = against(res, GIVEN), against(res, TUNED), against(res, MPC)
        rows.append(
            f"| {name} | {Path(res['problem']).stem} | "
            f"{t.get('model_from_step', 0) / 1e6:.2f} M of {t.get('timesteps', 0) / 1e6:.2f} M, "
            f"{t.get('wall_seconds', 0) / 60:.1f} min | {cost(res['policy'])} | "
            f"{cost(g)} | {cell(g)} | {cost(tu)} | {cell(tu)} | {cost(mp)} | {cell(mp)} |"
        )
    print(
        f"{a.episodes} held-out tasks (seeds {a.seed} ..), mean tracking_cost; "
        "differences are policy minus static gains, relative, with 95% intervals of the paired "
        "difference, the median of the per-task relative differences; wins: share of tasks "
        "where the policy's cost is lower; in brackets after a mean cost, the share of it held "
        "by the worst 1% of tasks.\n"
    )
    print(
        "| policy | acts on | model from step, of steps, run time | policy | given gains "
        "| vs given | tuned gains | vs tuned | MPC | vs MPC |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    path = Path(a.out_dir) / "models.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2))
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The README's results table: every shipped policy against the given (untuned) and the tuned
static gains on the same held-out tasks, with `diffsim evaluate`.

    python scripts/results_table.py [--episodes 1000] [--seed 7000000000] [--out-dir results/models]

Training episodes draw their seeds from splitmix64 of 0 .. num_envs - 1, the learning curves
use 3e9 .., the tuner trained on 0 .. 127 and 1e6 .. 1e6 + 255: the default seeds here are far
from all of them.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from diffsim_env.evaluate import evaluate
from diffsim_env.problem import bundled_models

GIVEN, TUNED = "random_tracks", "random_tracks_tuned"


def against(res: dict[str, Any], name: str) -> dict[str, Any]:
    """The policy's paired comparison with the static gains of problem ``name``."""
    if Path(res["problem"]).stem == name:
        return {**res["default"], "difference": res["difference"]}
    return res["baselines"][name]


def cell(d: dict[str, Any]) -> str:
    diff = d["difference"]
    m = diff["tracking_cost_policy_minus_default"]
    base = d["tracking_cost"]["mean"]
    lo, hi = (100 * v / base for v in m["ci95"])
    return (
        f"{100 * diff['relative_change']:+.1f}% [{lo:+.1f}, {hi:+.1f}], "
        f"wins {100 * diff['policy_better_fraction']:.0f}%"
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--seed", type=int, default=7_000_000_000)
    p.add_argument("--out-dir", default="results/models")
    a = p.parse_args()
    rows, out = [], {}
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
        tc = res["policy"]["tracking_cost"]
        g, tu = against(res, GIVEN), against(res, TUNED)
        rows.append(
            f"| {name} | {Path(res['problem']).stem} | "
            f"{t.get('model_from_step', 0) / 1e6:.2f} M of {t.get('timesteps', 0) / 1e6:.2f} M, "
            f"{t.get('wall_seconds', 0) / 60:.1f} min | {tc['mean']:.6f} | "
            f"{g['tracking_cost']['mean']:.6f} | {cell(g)} | "
            f"{tu['tracking_cost']['mean']:.6f} | {cell(tu)} |"
        )
    print(
        f"{a.episodes} held-out tasks (seeds {a.seed} ..), mean tracking_cost; "
        "differences are policy minus static gains, relative, with 95% intervals of the paired "
        "difference; wins: share of tasks where the policy's cost is lower.\n"
    )
    print(
        "| policy | acts on | model from step, of steps, run time | policy | given gains "
        "| vs given | tuned gains | vs tuned |"
    )
    print("|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    path = Path(a.out_dir) / "models.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2))
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

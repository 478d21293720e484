"""Benchmark `diffsim tune` as a user runs it: the whole command (start-up, trials, held-out
check), its default time budget against no limit and against the legacy cost, alternated
run by run on the same machine. Medians of --repeats runs.

    python scripts/bench_tune.py [--repeats 5] [--output results/bench_tune.json]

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

from diffsim_env.bench import machine

SETTINGS = {
    "defaults": [],
    "no time limit": ["--timeout", "0"],
    "defaults, --cost legacy": ["--cost", "legacy"],
}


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
        "trials": s["trials_in_study"],
        "improvement": s["heldout"]["improvement"]["relative"],
        "ci95_high": s["heldout"]["improvement"]["difference"]["ci95"][1],
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--output", default="results/bench_tune.json")
    a = p.parse_args()
    runs: dict[str, list[dict[str, float]]] = {k: [] for k in SETTINGS}
    for _ in range(a.repeats):
        for name, extra in SETTINGS.items():  # alternated: the same load for each setting
            runs[name].append(run_once(extra))
    res = {"machine": machine(), "repeats": a.repeats, "settings": {}}
    print("| setting | wall [s] (median, min-max) | trials | held-out improvement |")
    print("|---|---|---|---|")
    for name, rs in runs.items():
        w = [r["wall_seconds"] for r in rs]
        imp = [r["improvement"] for r in rs]
        res["settings"][name] = {
            "args": SETTINGS[name],
            "wall_seconds_median": statistics.median(w),
            "wall_seconds": w,
            "trials_median": statistics.median(r["trials"] for r in rs),
            "improvement_median": statistics.median(imp),
            "improvement": imp,
            "all_significant": all(r["ci95_high"] < 0 for r in rs),
        }
        print(
            f"| {name} | {statistics.median(w):.1f} ({min(w):.1f}-{max(w):.1f}) | "
            f"{statistics.median(r['trials'] for r in rs):.0f} | "
            f"{100 * statistics.median(imp):.1f}% (min {100 * min(imp):.1f}%) |"
        )
    out = Path(a.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

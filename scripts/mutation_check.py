"""A small mutation check: single plausible bugs, each applied to a scratch copy of the
committed tree, and the tests that claim to catch it run against it.

A mutant is *killed* when its tests fail, and *survives* when they pass: a result that could
turn silently wrong with every test green. Before any mutant, each test set runs on the
unmutated copy and must pass (a test that fails anyway kills nothing). Python mutants run on
the compiled core of the working tree; a mutant of the Rust core is rebuilt
(``cargo build --release --features python``, the Python tests) or run by ``cargo test``.

    python scripts/mutation_check.py [--only NAME ...] [--out docs/assets/mutation_check.json]

The scratch copy is ``git archive HEAD`` in a temporary directory (commit first); nothing of
the working tree is changed. Each test run is bounded by ``--timeout`` seconds (a mutant
that hangs its tests counts as killed, and is said).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Mutant:
    name: str
    file: str
    old: str
    new: str
    #: pytest node ids, or ``cargo:ARGS`` for a Rust test (``cargo test --release ARGS``).
    tests: tuple[str, ...]
    why: str

    @property
    def rust(self) -> bool:
        return self.file.endswith(".rs")


T = "tests/"
MUTANTS = [
    # The survivors of the probe (issue 33, item 4).
    Mutant(
        "t_quantile",
        "diffsim_env/stats.py",
        "stats.t.ppf(0.5 + level / 2, n - 1)",
        "stats.t.ppf(level, n - 1)",
        (T + "test_stats.py",),
        "a one-sided quantile: every interval narrower",
    ),
    Mutant(
        "significant_reversed",
        "diffsim_env/evaluate.py",
        '"significant": bool(diff.size > 1 and (dhi < 0 or dlo > 0))',
        '"significant": bool(diff.size > 1 and not (dhi < 0 or dlo > 0))',
        (T + "test_stats.py",),
        "evaluate's significant flag reversed",
    ),
    Mutant(
        "duplicate_header",
        "diffsim_env/identify.py",
        "if not header.strip() or len(set(names)) != len(names):",
        "if not header.strip():",
        (T + "test_log_checks.py::test_a_header_that_names_a_column_twice_is_refused",),
        "a log whose header names a column twice is read (the last one wins)",
    ),
    Mutant(
        "lock_recheck",
        "diffsim_env/active.py",
        "        _refuse_another_run(out, overwrite)\n        yield",
        "        yield",
        (T + "test_active.py::test_a_run_that_finished_in_the_window_before_the_lock_is_refused",),
        "two runs started together mix their files in one directory",
    ),
    Mutant(
        "seed_bound",
        "diffsim_env/cli.py",
        "if v < 0 or v >= 2**64:",
        "if v < 0 or v > 2**64:",
        (T + "test_cli.py::test_a_seed_is_any_64_bit_integer_and_no_more",),
        "--seed 2**64 accepted by the command line (the core's seeds are 64-bit)",
    ),
    Mutant(
        "csv_seed_float",
        "diffsim_env/evaluate.py",
        'f.write(f"{sd}," + ',
        'f.write(f"{float(sd):.17g}," + ',
        (T + "test_train_eval.py::test_seeds_at_the_top_of_the_range_are_written_exactly",),
        "seeds written through a float: 2**64 - 3 becomes 18446744073709551616",
    ),
    Mutant(
        "cost_pairing",
        "src/metrics.rs",
        "Self::new(pose, reference.at_tick(k + 1))",
        "Self::new(pose, reference.at_tick(k))",
        ("cargo:--test sim the_tracking_cost",),
        "the tracking cost pairs the pose with the reference one tick older",
    ),
    Mutant(
        "ref_wheel_one_wheel",
        "src/problem.rs",
        ".map(|w| w.r.abs().max(w.l.abs()))",
        ".map(|w| w.r.abs())",
        (T + "test_core_rules.py::test_the_peak_wheel_speed_is_either_wheels",),
        "the feasibility check looks at the right wheel only",
    ),
    # The model check and the log checks (issue 32 and item 1 of issue 33).
    Mutant(
        "check_no_bonferroni",
        "src/analysis/check.rs",
        "let alpha = opts.level / calibrated_tests as f64;",
        "let alpha = opts.level;",
        (T + "test_model_check.py",),
        "the model check's tests each at the whole level: false alarms several times the stated",
    ),
    Mutant(
        "check_turn_sign",
        "src/analysis/check.rs",
        "        pass: tg > 0.0,",
        "        pass: tg > -1e9,",
        (T + "test_model_check.py",),
        "left and right swapped passes the check",
    ),
    Mutant(
        "check_gain_band",
        "src/analysis/check.rs",
        "let half = (z2 * sd).max(0.1);",
        "let half = (z2 * sd).max(10.0);",
        (T + "test_model_check.py",),
        "a weak motor or encoders in deg/s pass the encoder-gain test",
    ),
    Mutant(
        "check_frozen",
        "src/analysis/check.rs",
        "        pass: logs.frozen <= 1,",
        "        pass: logs.frozen <= 100_000,",
        (T + "test_model_check.py",),
        "a frozen pose sensor passes",
    ),
    Mutant(
        "repeated_log",
        "diffsim_env/identify.py",
        "if a.shape == b.shape and np.array_equal(a, b, equal_nan=True):",
        "if False:",
        (T + "test_log_checks.py",),
        "diffsim identify a.csv a.csv counts one experiment twice",
    ),
    Mutant(
        "old_round_log",
        "diffsim_env/active.py",
        "if before.shape == new.shape and np.array_equal(before, new, equal_nan=True):",
        "if False:",
        (T + "test_log_checks.py",),
        "a plant that returns round 1's log again in round 2 is accepted",
    ),
    Mutant(
        "partial_log",
        "diffsim_env/active.py",
        "        if abs(len(new) - n) > (note is not None):\n            raise PlantError(",
        "        if False:\n            raise PlantError(",
        (T + "test_log_checks.py",),
        "a log of part of the experiment is fitted without a word",
    ),
    Mutant(
        "stale_relative_path",
        "diffsim_env/plant.py",
        "if path.exists() and beside.exists() and not os.path.samefile(path, beside):",
        "if False:",
        (T + "test_log_checks.py",),
        "a relative log path that names a stale file and a fresh one is read from either",
    ),
    Mutant(
        "mismatch_deployed",
        "diffsim_env/active.py",
        'if not mc["model_fits"] and not self.a["allow_mismatch"]:',
        'if not mc["model_fits"] and self.a["allow_mismatch"]:',
        (T + "test_model_check.py",),
        "the active loop deploys a model that fails its check",
    ),
]


def run(cmd: list[str], cwd: Path, env: dict[str, str], timeout: float) -> tuple[bool, str]:
    """Whether ``cmd`` passed, and the tail of its output (a time-out is a failure)."""
    try:
        r = subprocess.run(
            cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout, check=False
        )
    except subprocess.TimeoutExpired:
        return False, f"timed out after {timeout:g} s"
    return r.returncode == 0, (r.stdout + r.stderr)[-600:]


def tests_pass(
    tests: tuple[str, ...], work: Path, env: dict[str, str], timeout: float
) -> tuple[bool, str]:
    py = [t for t in tests if not t.startswith("cargo:")]
    cargo = [t.removeprefix("cargo:") for t in tests if t.startswith("cargo:")]
    for args in cargo:
        ok, out = run(["cargo", "test", "--release", *args.split()], work, env, timeout)
        if not ok:
            return False, out
    if py:
        cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", *py]
        return run(cmd, work, env, timeout)
    return True, ""


def build_core(work: Path, env: dict[str, str]) -> None:
    """The compiled module of ``work``'s Rust core, in place."""
    r = subprocess.run(
        ["cargo", "build", "--release", "--features", "python", "--lib"],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    if r.returncode != 0:
        raise RuntimeError(f"build failed:\n{r.stderr[-2000:]}")
    shutil.copy(work / "target/release/libdiffsim.so", work / "diffsim_env/_core.abi3.so")


def apply(work: Path, m: Mutant) -> str:
    """Apply ``m``; returns the file's original text."""
    path = work / m.file
    text = path.read_text()
    if text.count(m.old) != 1:
        raise SystemExit(f"mutant {m.name}: {m.file} holds its text {text.count(m.old)} times")
    path.write_text(text.replace(m.old, m.new))
    return text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="*", help="run only these mutants (by name)")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per test run")
    ap.add_argument("--out", type=Path, default=ROOT / "docs/assets/mutation_check.json")
    a = ap.parse_args()
    chosen = [m for m in MUTANTS if not a.only or m.name in a.only]
    unknown = set(a.only or ()) - {m.name for m in MUTANTS}
    if unknown:
        raise SystemExit(f"--only: no mutant named {', '.join(sorted(unknown))}")
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
    ).stdout.strip()
    with tempfile.TemporaryDirectory(prefix="diffsim-mutants-") as tmp:
        work = Path(tmp) / "tree"
        work.mkdir()
        archive = subprocess.run(["git", "archive", "HEAD"], cwd=ROOT, capture_output=True)
        subprocess.run(["tar", "-x", "-C", str(work)], input=archive.stdout, check=True)
        shutil.copy(ROOT / "diffsim_env/_core.abi3.so", work / "diffsim_env/_core.abi3.so")
        env = {**os.environ, "PYTHONPATH": str(work), "CARGO_TARGET_DIR": str(work / "target")}
        env.setdefault("CARGO_BUILD_JOBS", "1")
        # Python mutants first, on the working tree's core; then the Rust ones, each rebuilt.
        chosen.sort(key=lambda m: m.rust)
        for tests in dict.fromkeys(m.tests for m in chosen):
            ok, out = tests_pass(tests, work, env, a.timeout)
            if not ok:
                raise SystemExit(f"{' '.join(tests)} fail without any mutant:\n{out}")
        rows = []
        for m in chosen:
            original = apply(work, m)
            t0 = time.monotonic()
            try:
                if m.rust and any(not t.startswith("cargo:") for t in m.tests):
                    build_core(work, env)
                passed, out = tests_pass(m.tests, work, env, a.timeout)
            finally:
                (work / m.file).write_text(original)
            row = {
                "name": m.name,
                "file": m.file,
                "why": m.why,
                "tests": list(m.tests),
                "killed": not passed,
                "note": "" if passed or "timed out" not in out else out,
                "seconds": round(time.monotonic() - t0, 1),
            }
            rows.append(row)
            print(f"{'killed  ' if row['killed'] else 'SURVIVED'} {m.name}: {m.why}", flush=True)
    killed = sum(r["killed"] for r in rows)
    result = {
        "commit": commit,
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "killed": killed,
        "mutants": len(rows),
        "kill_rate": killed / len(rows) if rows else None,
        "rows": rows,
    }
    if not a.only:
        a.out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"{killed} of {len(rows)} mutants killed")
    sys.exit(0 if killed == len(rows) else 1)


if __name__ == "__main__":
    main()

"""`diffsim tune`: Optuna over batch_rollout, shared studies, held-out evaluation."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

optuna = pytest.importorskip("optuna")

from diffsim_env import batch_rollout, load_problem  # noqa: E402
from diffsim_env.tune import GAIN_NAMES, bounds, initial_design, training_seeds, tune  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def cli(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "diffsim_env", "tune", *args],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
        **kw,
    )


def trial_rows(path: Path) -> list[dict[str, str]]:
    with open(path) as f:
        return list(csv.DictReader(f))


def test_search_space_and_design():
    given = [5.0, 5.0, 3.5, 5.0, 5.0, 0.0, 0.0]
    box = bounds(given)
    assert box["kx"] == (0.5, 50.0) and box["ki_r"] == (1e-3, 10.0)
    design = initial_design(given, box)
    assert len(design) == 15
    assert design[0] == {**dict(zip(GAIN_NAMES, given, strict=True)), "ki_r": 1e-3, "ki_l": 1e-3}
    assert design[1]["kx"] == 1.25 and design[2]["kx"] == 20.0


@pytest.mark.parametrize("sampler", ["gp", "tpe", "cmaes"])
def test_short_run_improves_on_its_training_seeds(tmp_path, sampler):
    s = tune(
        "tune_benchmark",
        trials=40,
        realizations=16,
        sampler=sampler,
        seed=1,
        output=tmp_path,
        heldout_seeds=50,
        progress=False,
    )
    p = load_problem("tune_benchmark")
    seeds = training_seeds(1, 16)
    given = batch_rollout(p, p.gains, seeds)["tracking_cost"].mean()
    tuned = batch_rollout(p, s["tuned_gains"], seeds)["tracking_cost"].mean()
    assert s["training_cost"]["tuned"] == pytest.approx(tuned, rel=1e-12)
    assert tuned < given
    for f in ("tuned.yaml", "trials.csv", "convergence.pdf", "summary.json"):
        assert (tmp_path / f).is_file(), f
    # The tuned problem file is the input with the best gains.
    tuned_problem = load_problem(tmp_path / "tuned.yaml")
    assert tuned_problem.gains == pytest.approx(s["tuned_gains"])
    assert tuned_problem.to_dict()["robot"] == p.to_dict()["robot"]
    rows = trial_rows(tmp_path / "trials.csv")
    assert len(rows) == 40 and rows[0]["design"] == "0"
    ho = s["heldout"]
    assert ho["n"] == 50 and ho["seeds"][0] >= 2**40  # disjoint from the training seeds


@pytest.mark.parametrize("sampler", ["gp", "tpe"])
def test_same_seed_and_sampler_give_the_same_trials(tmp_path, sampler):
    runs = []
    for k in range(2):
        out = tmp_path / f"r{k}"
        tune(
            "tune_benchmark",
            trials=22,
            realizations=8,
            sampler=sampler,
            seed=3,
            output=out,
            heldout_seeds=10,
            progress=False,
        )
        runs.append(
            [
                [r[n] for n in GAIN_NAMES] + [r["tracking_cost"]]
                for r in trial_rows(out / "trials.csv")
            ]
        )
    assert runs[0] == runs[1]


def test_resuming_a_study_from_storage_continues_it(tmp_path):
    url = f"sqlite:///{tmp_path / 'study.db'}"
    a = tune(
        "tune_benchmark",
        trials=18,
        realizations=8,
        sampler="tpe",
        storage=url,
        study="resume",
        output=tmp_path / "a",
        heldout_seeds=10,
        progress=False,
    )
    b = tune(
        "tune_benchmark",
        trials=7,
        realizations=8,
        sampler="tpe",
        storage=url,
        study="resume",
        output=tmp_path / "b",
        heldout_seeds=10,
        progress=False,
    )
    assert a["trials_in_study"] == 18 and b["trials_in_study"] == 25
    rows = trial_rows(tmp_path / "b" / "trials.csv")
    assert [int(r["number"]) for r in rows] == list(range(25))
    # The screening design ran once, in the first run.
    assert sum(r["design"] != "" for r in rows) == 15
    assert b["training_cost"]["tuned"] <= a["training_cost"]["tuned"]


def two_workers(url: str, tmp_path: Path, study: str) -> list[dict[str, str]]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "diffsim_env",
                "tune",
                "--problem",
                "tune_benchmark",
                "--trials",
                "20",
                "--realizations",
                "8",
                "--sampler",
                "tpe",
                "--seed",
                str(k),
                "--storage",
                url,
                "--study",
                study,
                "--heldout",
                "10",
                "--quiet",
                "--output",
                str(tmp_path / f"w{k}"),
            ],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for k in range(2)
    ]
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
    s = optuna.load_study(study_name=study, storage=url)
    done = [t for t in s.trials if t.value is not None]
    assert len(done) == 40
    return [t.user_attrs["worker"] for t in done]


def test_two_processes_share_a_sqlite_study(tmp_path):
    workers = two_workers(f"sqlite:///{tmp_path / 'shared.db'}", tmp_path, "shared")
    assert len(set(workers)) == 2
    assert sorted(workers.count(w) for w in set(workers)) == [20, 20]


def test_two_processes_share_a_postgresql_study(tmp_path):
    url = os.environ.get("DIFFSIM_TEST_POSTGRES_URL")
    if not url:
        if os.environ.get("DIFFSIM_REQUIRE_POSTGRES") == "1":
            pytest.fail("DIFFSIM_REQUIRE_POSTGRES=1 but DIFFSIM_TEST_POSTGRES_URL is not set")
        pytest.skip("no PostgreSQL server (set DIFFSIM_TEST_POSTGRES_URL; .ci/run starts one)")
    study = f"pg-{os.getpid()}"
    workers = two_workers(url, tmp_path, study)
    assert len(set(workers)) == 2
    optuna.delete_study(study_name=study, storage=url)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--trials", "0"], "--trials must be >= 1, got 0"),
        (["--realizations", "0"], "--realizations must be >= 1"),
        (["--sampler", "annealing"], "--sampler: expected one of gp, tpe, cmaes, got 'annealing'"),
        (["--storage", "postgresql://nobody@127.0.0.1:1/nothing"], "--storage: cannot open"),
        (["--storage", "notadb://x"], "--storage: cannot open"),
        (["--timeout", "-1"], "--timeout must be > 0"),
        (["--cost", "mean"], "--cost: invalid choice: 'mean'"),
        (["--problem", "nope"], "no bundled problem 'nope'"),
    ],
)
def test_bad_arguments_are_one_clear_line(tmp_path, args, message):
    r = cli(*args, "--output", str(tmp_path / "out"), "--quiet")
    assert r.returncode == 2, r.stderr
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and message in lines[0], r.stderr
    assert not (tmp_path / "out").exists()


def test_heldout_result_of_the_benchmark_beats_the_jax_baseline(tmp_path):
    """The README's figure, at a smaller budget: GP, 64 realizations, 1000 held-out seeds."""
    s = tune(
        "tune_benchmark",
        trials=60,
        realizations=64,
        sampler="gp",
        seed=0,
        output=tmp_path,
        heldout_seeds=1000,
        progress=False,
    )
    imp = s["heldout"]["improvement"]
    assert imp["difference"]["ci95"][1] < 0  # significantly better on fresh seeds
    assert np.isfinite(imp["relative"]) and imp["relative"] > 0.05


def test_legacy_cost_tunes_and_reports_the_legacy_metric(tmp_path):
    s = tune(
        "tune_benchmark",
        trials=16,
        realizations=8,
        seed=3,
        output=tmp_path,
        heldout_seeds=50,
        progress=False,
        cost="legacy",
    )
    assert s["metric"] == "tracking_cost_legacy" and s["cost"] == "legacy"
    # A shared study never mixes the two objectives: the cost is part of its default name.
    assert s["study"].endswith("-legacy")
    p = load_problem("tune_benchmark")
    seeds = training_seeds(3, 8)
    given = batch_rollout(p, [p.gains], seeds)
    # The study minimized the legacy cost: its given-gains trial has the legacy value.
    assert s["training_cost"]["given"] == pytest.approx(
        float(given["tracking_cost_legacy"].mean()), rel=1e-12
    )
    assert s["training_cost"]["given"] != pytest.approx(float(given["tracking_cost"].mean()))
    ho = s["heldout"]
    assert ho["metric"] == "tracking_cost_legacy"
    for k in ("given", "tuned"):
        assert ho[k]["tracking_cost_legacy"]["mean"] > 0 and ho[k]["tracking_cost"]["mean"] > 0
    header = (tmp_path / "trials.csv").read_text().splitlines()[0]
    assert header.split(",")[1] == "tracking_cost_legacy"

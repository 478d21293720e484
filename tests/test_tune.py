"""`diffsim tune`: gradient descent on exact derivatives and Optuna over batch_rollout, shared
studies, held-out evaluation, and `fit`, the tuning alone."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

optuna = pytest.importorskip("optuna")

from conftest import run_cli  # noqa: E402

from diffsim_env import batch_rollout, load_problem, sensitivities  # noqa: E402
from diffsim_env.tune import (  # noqa: E402
    GAIN_NAMES,
    SAMPLERS,
    TuneError,
    bounds,
    fit,
    initial_design,
    training_seeds,
    tune,
)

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


def tune_benchmark(output: Path, **kw) -> dict:
    """A quiet ``tune`` of the bundled tune_benchmark problem into ``output``."""
    return tune("tune_benchmark", output=output, progress=False, **kw)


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


@pytest.mark.parametrize("sampler", ["gradient", "gp", "tpe", "cmaes"])
def test_short_run_improves_on_its_training_seeds(tmp_path, sampler):
    s = tune_benchmark(
        tmp_path, trials=40, realizations=16, sampler=sampler, seed=1, heldout_seeds=50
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
    assert len(rows) == s["trials_in_study"] == 40 and rows[0]["design"] == "0"
    assert s["sampler"] == sampler
    ho = s["heldout"]
    assert ho["n"] == 50 and ho["seeds"][0] >= 2**40  # disjoint from the training seeds


@pytest.mark.parametrize("sampler", ["gradient", "gp", "tpe"])
def test_same_seed_and_sampler_give_the_same_trials(tmp_path, sampler):
    runs = []
    for k in range(2):
        out = tmp_path / f"r{k}"
        tune_benchmark(out, trials=22, realizations=8, sampler=sampler, seed=3, heldout_seeds=10)
        runs.append(
            [
                [r[n] for n in GAIN_NAMES] + [r["tracking_cost"]]
                for r in trial_rows(out / "trials.csv")
            ]
        )
    assert runs[0] == runs[1]


def test_resuming_a_study_from_storage_continues_it(tmp_path):
    url = f"sqlite:///{tmp_path / 'study.db'}"
    shared = dict(realizations=8, sampler="tpe", storage=url, study="resume", heldout_seeds=10)
    a = tune_benchmark(tmp_path / "a", trials=18, **shared)
    b = tune_benchmark(tmp_path / "b", trials=7, **shared)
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
                "--timeout",
                "0",  # 20 trials each, however loaded the machine (no time budget)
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
        (["--realizations", "100000000"], "--realizations must be an integer in [1, 100000]"),
        (["--heldout", "100000000"], "--heldout must be an integer in [2, 100000]"),
        (["--timeout", "inf"], "--timeout must be finite and > 0"),
        (
            ["--sampler", "annealing"],
            "--sampler: expected one of gradient, gp, tpe, cmaes, got 'annealing'",
        ),
        (
            ["--sampler", "gradient", "--storage", "sqlite:///x.db"],
            "--storage: the gradient sampler does not use Optuna storage",
        ),
        (
            ["--problem", "random_tracks_mpc", "--sampler", "gradient"],
            "--sampler gradient: the problem's controller (controller.type: mpc) has no derivatives",
        ),
        (["--storage", "postgresql://nobody@127.0.0.1:1/nothing"], "--storage: cannot open"),
        (["--storage", "notadb://x"], "--storage: cannot open"),
        (["--timeout", "-1"], "--timeout must be finite and > 0"),
        (["--cost", "mean"], "--cost: invalid choice: 'mean'"),
        (["--problem", "nope"], "no bundled problem 'nope'"),
        (
            ["--filter", "--sampler", "gradient"],
            "--sampler gradient: it differentiates the gains only, not the filter's",
        ),
        (
            ["--filter", "--problem", "dead_reckoning"],
            "--filter: the problem's estimator is dead reckoning",
        ),
    ],
)
def test_bad_arguments_are_one_clear_line(tmp_path, args, message):
    r = cli(*args, "--output", str(tmp_path / "out"), "--quiet")
    assert r.returncode == 2, r.stderr
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and message in lines[0], r.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("sampler", ["gradient", "gp"])
def test_heldout_result_of_the_benchmark_beats_the_jax_baseline(tmp_path, sampler):
    """The README's figure, at a smaller budget: 64 realizations, 1000 held-out seeds."""
    s = tune_benchmark(
        tmp_path, trials=60, realizations=64, sampler=sampler, seed=0, heldout_seeds=1000
    )
    imp = s["heldout"]["improvement"]
    assert imp["difference"]["ci95"][1] < 0  # significantly better on fresh seeds
    assert np.isfinite(imp["relative"]) and imp["relative"] > 0.05


def test_legacy_cost_tunes_and_reports_the_legacy_metric(tmp_path):
    s = tune_benchmark(tmp_path, trials=16, realizations=8, seed=3, heldout_seeds=50, cost="legacy")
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


# --- the gradient sampler and fit --------------------------------------------------------


def test_gradient_lowers_the_training_cost_within_its_trials_inside_the_box():
    p = load_problem("tune_benchmark")
    seeds = training_seeds(2, 8)
    box = bounds(p.gains)
    r = fit(p, seeds, sampler="gradient", trials=30)
    assert r["sampler"] == "gradient" and r["evaluations"] == len(r["trials"]) <= 30
    # 15 design rows, then descents: the best beats the given gains and the best design row.
    design_best = min(t["cost"] for t in r["trials"] if t["design"] is not None)
    given = float(batch_rollout(p, p.gains, seeds)["tracking_cost"].mean())
    assert r["cost"] < design_best < given
    assert r["cost"] == pytest.approx(
        float(batch_rollout(p, r["values"], seeds)["tracking_cost"].mean()), rel=1e-12
    )
    assert r["descents"] and r["descents"][0]["design"] == int(
        np.argmin([t["cost"] for t in r["trials"][:15]])
    )
    for t in r["trials"]:
        for n, v in zip(GAIN_NAMES, t["values"], strict=True):
            assert box[n][0] <= v <= box[n][1], (n, v)


def test_gradient_stops_at_its_box_when_the_descent_leaves_it():
    """From a start at the box's corner the projected descent stays on the box."""
    p = load_problem("tune_benchmark")
    box = bounds(p.gains)
    corner = [box[n][1] * 10 for n in GAIN_NAMES]  # clipped into the box: its upper corner
    r = fit(p, training_seeds(0, 4), sampler="gradient", trials=25, start=corner)
    assert r["trials"][0]["values"] == [box[n][1] for n in GAIN_NAMES]
    for t in r["trials"]:
        assert all(
            box[n][0] <= v <= box[n][1] for n, v in zip(GAIN_NAMES, t["values"], strict=True)
        )
    assert r["cost"] < r["start_cost"]


def test_gradient_tunes_the_legacy_cost():
    p = load_problem("tune_benchmark")
    seeds = training_seeds(4, 8)
    r = fit(p, seeds, cost="legacy", sampler="gradient", trials=30)
    assert r["metric"] == "tracking_cost_legacy"
    out = batch_rollout(p, [p.gains, r["values"]], seeds)
    assert r["cost"] == pytest.approx(float(out["tracking_cost_legacy"][1].mean()), rel=1e-12)
    assert r["cost"] < float(out["tracking_cost_legacy"][0].mean())
    assert r["cost"] < min(t["cost"] for t in r["trials"] if t["design"] is not None)


def test_legacy_cost_derivative_matches_central_differences():
    gains = [4.0, 6.0, 3.0, 5.0, 5.0, 0.05, 0.05]
    seeds = [3, 8]
    out = sensitivities("tune_benchmark", list(GAIN_NAMES), seeds, gains=gains)
    m = out["metric_names"].index("tracking_cost_legacy")
    assert out["metric_names"][:4] == ["tracking_cost", "rms_pos", "rms_heading", "final_error"]
    p = load_problem("tune_benchmark")
    plain = batch_rollout(p, gains, seeds)["tracking_cost_legacy"][0]
    assert np.array_equal(out["metrics"][:, m], plain)
    for i in range(7):
        h = 1e-4 * gains[i]
        rows = np.array([gains, gains])
        rows[0, i] += h
        rows[1, i] -= h
        c = batch_rollout(p, rows, seeds)["tracking_cost_legacy"]
        fd = (c[0] - c[1]) / (2 * h)
        exact = out["metrics_jac"][:, m, i]
        assert np.allclose(fd, exact, rtol=1e-5, atol=1e-12), (GAIN_NAMES[i], fd, exact)


def test_mpc_problems_refuse_the_gradient_and_default_to_gp():
    seeds = training_seeds(0, 2)
    with pytest.raises(TuneError, match=r"controller \(controller.type: mpc\) has no derivatives"):
        fit("random_tracks_mpc", seeds, sampler="gradient", trials=3)
    r = fit("random_tracks_mpc", seeds, trials=3)
    assert r["sampler"] == "gp" and r["key"] == "mpc_weights" and r["evaluations"] == 3


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"trials": 0}, "--trials must be >= 1"),
        ({"trials": 2.5}, "--trials must be >= 1"),
        ({"timeout": 0}, "--timeout must be finite and > 0"),
        ({"timeout": float("inf")}, "--timeout must be finite and > 0"),
        ({"timeout": float("nan")}, "--timeout must be finite and > 0"),
        ({"seed": -1}, "--seed must be in"),
        ({"cost": "mean"}, "--cost: expected one of aligned, legacy"),
        ({"sampler": "sgd"}, "--sampler: expected one of gradient, gp, tpe, cmaes"),
        ({"method": "newton"}, "method: expected one of lbfgs, adam"),
        ({"seeds": []}, "seeds: expected a non-empty 1-D array"),
        ({"seeds": [-1, 2]}, "seeds: expected"),
        ({"seeds": [[1, 2]]}, "seeds: expected"),
        ({"start": [1.0, 2.0]}, "start: expected 7 finite values"),
        ({"start": [1.0] * 6 + [float("nan")]}, "start: expected 7 finite values"),
        ({"storage": "sqlite:///x.db"}, "--storage: the gradient sampler"),
    ],
)
def test_fit_names_the_bad_argument(kwargs, message):
    args = {"seeds": training_seeds(0, 2), "sampler": "gradient", "trials": 3, **kwargs}
    with pytest.raises(TuneError) as e:
        fit("tune_benchmark", **args)
    assert message in str(e.value)


@pytest.mark.parametrize("sampler", SAMPLERS)
def test_fit_works_for_every_sampler(sampler):
    p = load_problem("tune_benchmark")
    seeds = training_seeds(5, 8)
    start = [4.0, 6.0, 3.0, 5.0, 5.0, 0.1, 0.1]
    r = fit(p, seeds, cost="aligned", sampler=sampler, trials=22, start=start)
    assert set(r) >= {"values", "cost", "evaluations", "wall", "names", "sampler", "trials"}
    assert r["sampler"] == sampler and r["names"] == list(GAIN_NAMES)
    assert 15 < r["evaluations"] <= 22 and r["wall"] > 0
    # The design is centred on the start; the result is no worse than it, and exact.
    assert r["trials"][0]["values"] == pytest.approx(start) and r["trials"][0]["design"] == 0
    out = batch_rollout(p, [start, r["values"]], seeds)["tracking_cost"].mean(axis=1)
    assert r["start_cost"] == pytest.approx(out[0], rel=1e-12)
    assert r["cost"] == pytest.approx(out[1], rel=1e-12) and r["cost"] <= out[0]
    assert r["cost"] == min(t["cost"] for t in r["trials"])


def test_the_cli_prints_an_mpc_problems_table(tmp_path):
    # The table names the knobs' key (MPC's weights); it read the gains' and failed after the
    # outputs were written.
    r = run_cli(
        "tune", "--problem", "random_tracks_mpc", "--trials", "2", "--realizations", "2",
        "--heldout", "2", "--output", str(tmp_path / "out"),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "| mpc_weights | position, heading, effort, rate |" in r.stdout
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["key"] == "mpc_weights"


@pytest.mark.parametrize("problem", ["tune_benchmark", "random_tracks_mpc"])
def test_the_filters_process_noise_is_a_knob_after_the_laws(problem):
    p = load_problem(problem)
    law, k = p.knobs, p.tuning_knobs(filter=True)
    est = p.to_dict()["estimator"]
    assert k["names"] == [*law["names"], "proc_pos_std", "proc_theta_std"]
    assert k["values"] == [*law["values"], est["proc_pos_std"], est["proc_theta_std"]]
    seeds = np.arange(4)
    plain = batch_rollout(p, [law["values"]], seeds)["tracking_cost"]
    assert (batch_rollout(p, [k["values"]], seeds, filter=True)["tracking_cost"] == plain).all()
    row = [*law["values"], 0.25 * est["proc_pos_std"], 4 * est["proc_theta_std"]]
    other = batch_rollout(p, [row], seeds, filter=True)["tracking_cost"]
    assert (other != plain).all()
    # The problem with those values, written out and read again, runs the same episodes: the
    # filter as well as the law is rebuilt from the changed configuration.
    q = p.with_knobs(row, filter=True)
    assert q.to_dict()["estimator"]["proc_pos_std"] == 0.25 * est["proc_pos_std"]
    again = load_problem(q.to_dict())
    assert (batch_rollout(again, None, seeds)["tracking_cost"] == other).all()
    with pytest.raises(ValueError, match=r"knobs\[0\]\.proc_pos_std: must be > 0"):
        batch_rollout(p, [[*law["values"], 0.0, 1.0]], seeds, filter=True)
    with pytest.raises(ValueError, match=r"needs \d+ values \(.*proc_theta_std\), got"):
        batch_rollout(p, [law["values"]], seeds, filter=True)


def test_tune_with_the_filter_writes_its_process_noise(tmp_path):
    s = tune_benchmark(
        tmp_path / "o", trials=20, realizations=4, heldout_seeds=20, sampler="cmaes",
        filter=True,
    )  # fmt: skip
    assert s["filter"] and s["key"] == "gains_filter" and len(s["tuned_gains_filter"]) == 9
    assert s["tuned"][-2:] == ["proc_pos_std", "proc_theta_std"]
    tuned = load_problem(tmp_path / "o" / "tuned.yaml").to_dict()
    assert tuned["estimator"]["proc_pos_std"] == s["tuned_gains_filter"][7]
    assert tuned["controller"]["gains"] == s["tuned_gains_filter"][:7]
    assert s["training_cost"]["tuned"] <= s["training_cost"]["given"]

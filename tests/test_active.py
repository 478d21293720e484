"""The active-learning loop (``diffsim active``, ``diffsim_env.active_tune``): a simulated plant,
a command plant in a subprocess, a callable plant, its outputs, its stopping rule, and plants
that fail (one line naming the round, the finished rounds kept)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import diffsim_env
from diffsim_env.active import ActiveError, PlantError, SimulatedPlant, active_tune
from diffsim_env.identify import DEFAULT_PARAMETERS, MAX_LOG_BYTES

DATA = Path(__file__).parent / "data"
MODEL = DATA / "active_model.yaml"
PLANT = DATA / "active_plant.yaml"
COMMAND = f"{sys.executable} {DATA / 'plant_command.py'}"
#: Small settings: the loop's work is bounded by these counts.
SMALL = dict(
    candidates=3, realizations=4, trials=6, posterior_draws=3, predict_seeds=2, true_seeds=20
)


def _cli(plant: str, out: Path, *extra: str) -> subprocess.CompletedProcess:
    """``diffsim active`` in a subprocess on the model with small settings."""
    cmd = [sys.executable, "-m", "diffsim_env", "active", "--plant", plant, "--problem"]
    small = ["--candidates", "3", "--realizations", "4", "--trials", "4"]
    return subprocess.run(
        [*cmd, str(MODEL), *small, "--output", str(out), *extra],
        capture_output=True,
        text=True,
        timeout=600,
    )


def _truth() -> dict[str, float]:
    r = diffsim_env.load_problem(PLANT).to_dict()["robot"]
    return {"robot.wheel_radius": r["wheel_radius"], "robot.base_diameter": r["base_diameter"]}


def test_a_simulated_plant_is_identified_and_the_outputs_are_written(tmp_path):
    s = active_tune(PLANT, MODEL, budget=2, seed=3, output=tmp_path, **SMALL)
    assert [r["round"] for r in s["rounds"]] == [0, 1, 2]
    assert s["stopped"] == "budget of 2 experiment(s) used"
    last = s["rounds"][-1]
    # Wheel radius +8 %, base -10 % against the model: found within 2 % after two tracks, and
    # the interval is reported with every estimate.
    for name, true in _truth().items():
        est = last["estimates"][name]
        assert abs(est["value"] - true) / true < 0.02, (name, est, true)
        # The interval narrows as the experiments add up.
        first = s["rounds"][1]["estimates"][name]
        assert 0 < est["std"] < first["std"], (name, est, first)
    assert set(last["estimates"]) == set(diffsim_env.active.IDENTIFIED)
    # The deployed controller: the task with the identified robot in robot and estimator, and
    # the final gains.
    tuned = diffsim_env.load_problem(tmp_path / "tuned.yaml").to_dict()
    assert tuned["controller"]["gains"] == pytest.approx(last["gains"])
    r = last["estimates"]["robot.wheel_radius"]["value"]
    assert tuned["robot"]["wheel_radius"] == pytest.approx(r)
    assert tuned["estimator"]["wheel_radius"] == pytest.approx(r)
    assert tuned["estimator"]["noise_angle"] == pytest.approx(last["noise"][2])
    assert "sensors" not in tuned
    # With a simulated plant the true cost is known, and identification beats the model alone.
    assert last["true_cost"]["mean"] < s["rounds"][0]["true_cost"]["mean"]
    assert last["predicted_cost"]["std"] > 0
    # tuned.yaml on the plant is the last round's true cost.
    plant = SimulatedPlant(PLANT)
    seeds = np.arange(20, dtype=np.uint64) + np.uint64(diffsim_env.active.TRUE_SEED0)
    again = diffsim_env.batch_rollout(plant.on(tmp_path / "tuned.yaml"), None, seeds)
    assert again["tracking_cost"][0].mean() == pytest.approx(last["true_cost"]["mean"], rel=1e-12)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert [r["round"] for r in on_disk["rounds"]] == [0, 1, 2]
    rows = (tmp_path / "rounds.csv").read_text().splitlines()
    assert len(rows) == 4 and rows[0].startswith("round,experiments")
    for k in (1, 2):
        assert (tmp_path / "experiments" / f"round_{k}.yaml").is_file()
        assert (tmp_path / "experiments" / f"round_{k}.csv").is_file()
    assert (tmp_path / "active.pdf").read_bytes()[:4] == b"%PDF"


def test_the_loop_is_deterministic_and_each_criterion_picks_its_best_candidate():
    a = active_tune(PLANT, MODEL, budget=1, seed=5, output=None, pdf=False, **SMALL)
    b = active_tune(PLANT, MODEL, budget=1, seed=5, output=None, pdf=False, **SMALL)
    assert a["rounds"][1]["gains"] == b["rounds"][1]["gains"]
    assert a["rounds"][1]["experiment"]["label"] == b["rounds"][1]["experiment"]["label"]
    for c in ("C", "D"):
        s = active_tune(
            PLANT,
            MODEL,
            budget=2,
            seed=5,
            output=None,
            pdf=False,
            criterion=c,
            **{**SMALL, "candidates": 6},
        )
        # Round 2 (after a prior): the experiment run is the best-scored candidate.
        exp = s["rounds"][2]["experiment"]
        assert exp["score"] == exp["best_score"], (c, exp)
    r = active_tune(
        PLANT, MODEL, budget=1, seed=5, output=None, pdf=False, criterion="random", **SMALL
    )
    assert r["rounds"][1]["experiment"]["label"].startswith("track seed")


def test_stop_below_stops_exactly_when_the_predicted_gain_falls_below_it():
    kw = dict(budget=2, seed=1, output=None, pdf=False, **SMALL)
    # The gain one more experiment is predicted to bring after the first (the stop rule's
    # number, reported whether or not it stops).
    full = active_tune(PLANT, MODEL, stop_below=0.0, **kw)
    gain = full["rounds"][1]["predicted_gain"]
    assert gain is not None and gain > 0
    assert len(full["rounds"]) == 3
    stop = active_tune(PLANT, MODEL, stop_below=gain * 1.001, **kw)
    assert len(stop["rounds"]) == 2
    assert stop["stopped"].startswith("round 2: one more experiment")
    go = active_tune(PLANT, MODEL, stop_below=gain * 0.999, **kw)
    assert len(go["rounds"]) == 3
    # The rule works with every criterion (the gradient is computed for it).
    d = active_tune(PLANT, MODEL, stop_below=1.0, criterion="random", **kw)
    assert len(d["rounds"]) == 2 and d["rounds"][1]["predicted_gain"] is not None


def test_a_command_plant_in_a_subprocess(tmp_path):
    s = active_tune(COMMAND, MODEL, budget=1, seed=0, output=tmp_path, pdf=False, **SMALL)
    # Only logs come back from a command: no true cost, but the robot is found all the same.
    assert s["rounds"][1]["true_cost"] is None
    est = s["rounds"][1]["estimates"]
    for name, true in _truth().items():
        assert abs(est[name]["value"] - true) / true < 0.03, (name, est[name], true)
    assert (tmp_path / "experiments" / "round_1.csv").is_file()


def test_sensors_noisier_than_specified_are_identified_and_deployed(tmp_path):
    s = active_tune(DATA / "active_noisy_plant.yaml", MODEL, budget=1, output=tmp_path, **SMALL)
    truth = diffsim_env.load_problem(DATA / "active_noisy_plant.yaml").to_dict()["sensors"]
    enc, pos, angle = s["rounds"][1]["noise"]
    # Three times the data sheet, found within 10 %; the deployed filter assumes it.
    for got, name in ((enc, "enc_angle_noise"), (pos, "noise_pos"), (angle, "noise_angle")):
        assert abs(got / truth[name] - 1) < 0.1, (name, got, truth[name])
    tuned = diffsim_env.load_problem(tmp_path / "tuned.yaml").to_dict()["estimator"]
    assert tuned["noise_pos"] == pytest.approx(pos)


def test_a_callable_plant(tmp_path):
    hidden = SimulatedPlant(PLANT)
    calls = []

    def drive(experiment: Path) -> Path:
        calls.append(experiment)
        log = tmp_path / f"log_{len(calls)}.csv"
        return hidden(experiment, log, len(calls))

    s = active_tune(drive, MODEL, budget=2, seed=0, output=tmp_path / "out", pdf=False, **SMALL)
    assert len(calls) == 2 and len(s["rounds"]) == 3


@pytest.mark.parametrize(
    "extra, message",
    [
        ("--fail-after 1", "round 2: the plant command exited with status 3: motor driver"),
        ("--drop-column meas_theta", "round 1: "),
        ("--sleep 120", "round 1: the plant command took longer than 5 s"),
        ("--drop-column all", "round 1: "),
    ],
)
def test_a_failing_plant_is_one_line_naming_the_round_and_keeps_the_rounds(
    tmp_path, extra, message
):
    out = tmp_path / "out"
    timeout = "5" if "sleep" in extra else "600"
    r = _cli(f"{COMMAND} {extra}", out, "--budget", "2", "--plant-timeout", timeout)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("diffsim active: error: "), lines
    assert message in lines[0], lines[0]
    if "meas_theta" in extra:
        assert "meas_theta" in lines[0]
    if "all" in extra:
        assert "no rows of data" in lines[0], lines[0]
    done = json.loads((out / "summary.json").read_text())["rounds"]
    assert [x["round"] for x in done] == ([0, 1] if "fail-after" in extra else [0])
    assert (out / "tuned.yaml").is_file()


def test_the_cli_runs_a_simulated_plant(tmp_path):
    r = _cli(str(PLANT), tmp_path, "--budget", "1")
    assert r.returncode == 0, r.stderr
    assert "wheel_radius" in r.stdout and "true cost" in r.stdout
    for name in ("tuned.yaml", "summary.json", "rounds.csv", "active.pdf"):
        assert (tmp_path / name).is_file(), name


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"budget": 0}, "budget"),
        ({"criterion": "X"}, "criterion"),
        ({"candidates": 1}, "candidates"),
        ({"stop_below": float("nan")}, "stop_below"),
        ({"cost": "median"}, "cost"),
        ({"candidates": 101}, "candidates"),
        ({"budget": 100}, "budget"),
        ({"plant_timeout": 0}, "plant_timeout"),
    ],
)
def test_bad_arguments_name_themselves(kwargs, field):
    with pytest.raises(ActiveError, match=field):
        active_tune(PLANT, MODEL, output=None, **kwargs)


def test_bad_problems_are_named(tmp_path):
    d = diffsim_env.load_problem(MODEL).to_dict()
    d["estimator"]["type"] = "dr"
    with pytest.raises(ActiveError, match=r"estimator\.type"):
        active_tune(PLANT, d, output=None)
    with pytest.raises(ActiveError, match="randomize"):
        SimulatedPlant("random_tracks")
    with pytest.raises(ActiveError, match=r"problem: randomize\.noise"):
        active_tune(PLANT, "random_tracks", output=None)
    other = diffsim_env.load_problem(MODEL).to_dict()
    other["time_step"] = 0.02
    with pytest.raises(ActiveError, match="time_step"):
        active_tune(PLANT, MODEL, task=other, output=None)
    with pytest.raises(PlantError, match="round 1: the plant returned no log path"):
        active_tune(lambda _p: None, MODEL, budget=1, output=tmp_path, pdf=False, **SMALL)


def test_a_sensors_section_is_the_truth_and_identification_finds_it():
    """The noisier hidden robot: three times the noise its estimator assumes."""
    d = diffsim_env.load_problem(MODEL).to_dict()
    d["sensors"] = {"noise_angle": 0.09}
    p = diffsim_env.Problem.from_dict(d)
    assert p.to_dict()["sensors"] == {"noise_angle": 0.09}
    assert "sensors:" in p.to_yaml()
    sim = diffsim_env.Simulator(p, seed=1)
    sim.run()
    log = sim.log()
    res = diffsim_env.identify(p, [log], [*DEFAULT_PARAMETERS, "sensors.noise_angle"])
    est = res["estimates"]["sensors.noise_angle"]
    assert abs(est["value"] - 0.09) < 3 * est["std"] + 0.01, est
    assert res["noise"][2] == est["value"]
    with pytest.raises(ValueError, match=r"sensors\.noise_pos"):
        diffsim_env.Problem.from_dict({**d, "sensors": {"noise_pos": -1.0}})
    with pytest.raises(ValueError, match="sensors"):
        diffsim_env.Problem.from_dict({**d, "sensors": {"noise": 1.0}})


# ---- issue 26: arguments, outputs, logs and results that are not what they seem ------------


@pytest.mark.parametrize(
    ("flag", "value", "message"),
    [
        ("--plant-timeout", "inf", "--plant-timeout: must be a number of seconds in (0, 86400]"),
        ("--plant-timeout", "nan", "--plant-timeout: must be a number of seconds"),
        ("--plant-timeout", "1e9", "--plant-timeout: must be a number of seconds"),
        ("--realizations", "1000000000", "--realizations: must be in [1, 1024], got 1000000000"),
        ("--trials", "5000", "--trials: must be in [1, 1000]"),
        ("--realizations", "-1", "--realizations: must be in [1, 1024], got -1"),
        ("--candidates", "1", "--candidates: must be in [2, 100], got 1"),
        ("--seed", "-1", "--seed: must be an integer in [0, 2**32), got -1"),
        ("--plant", "python -m 'x", "--plant: cannot split the command"),
        ("--plant", "missing.yaml", "--plant: no such file 'missing.yaml'"),
        ("--plant", "no-such-robot-driver --go", "--plant: the command 'no-such-robot-driver'"),
        ("--problem", "missing.yaml", "--problem: no such file 'missing.yaml'"),
    ],
)
def test_bad_cli_arguments_are_named_as_typed_before_any_output(tmp_path, flag, value, message):
    out = tmp_path / "out"
    args = {"--plant": str(PLANT), "--problem": str(MODEL), flag: value}
    cmd = [sys.executable, "-m", "diffsim_env", "active", *[x for kv in args.items() for x in kv]]
    r = subprocess.run([*cmd, "--output", str(out)], capture_output=True, text=True, timeout=300)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert lines[0].startswith(f"diffsim active: error: {message}"), lines[0]
    assert "num_envs" not in lines[0] and "plant_timeout" not in lines[0]
    assert not out.exists()


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"plant_timeout": float("inf")}, "plant_timeout"),
        ({"plant_timeout": float("nan")}, "plant_timeout"),
        ({"realizations": 10**9}, "realizations"),
        ({"posterior_draws": 10**6}, "posterior_draws"),
        ({"true_seeds": 10**7}, "true_seeds"),
        ({"budget": 1.0}, "budget"),
        ({"overwrite": "yes"}, "overwrite"),
        ({"sampler": "annealing"}, "sampler"),
        ({"output": 123}, "output"),
        ({"say": None}, "say"),
    ],
)
def test_bounds_of_the_loop_name_the_argument(tmp_path, kwargs, field):
    with pytest.raises(ActiveError, match=f"^{field}: "):
        active_tune(PLANT, MODEL, **{"output": tmp_path / "out", **kwargs})
    assert not (tmp_path / "out").exists()


def test_numpy_integers_are_accepted():
    small = {k: np.int64(v) for k, v in SMALL.items()}
    s = active_tune(
        PLANT, MODEL, budget=np.int32(1), seed=np.uint8(3), output=None, pdf=False, **small
    )
    assert len(s["rounds"]) == 2 and s["seed"] == 3


def _log_of_round(tmp_path, experiment=MODEL):
    """A valid plant log (the hidden robot driving the experiment: the model's own track by
    default)."""
    log = tmp_path / "good.csv"
    SimulatedPlant(PLANT)(experiment, log, 1)
    return log


@pytest.mark.parametrize("kind", ["directory", "fifo", "binary", "huge", "long", "number"])
def test_a_log_that_is_no_text_file_is_a_plant_error_naming_the_round(tmp_path, kind):
    import os

    bad = tmp_path / f"log_{kind}"
    if kind == "directory":
        bad.mkdir()
        expect = "is a directory, not a log file"
    elif kind == "fifo":
        os.mkfifo(bad)  # reading it would block forever
        expect = "is not a regular file"
    elif kind == "binary":
        bad.write_bytes(_log_of_round(tmp_path).read_bytes()[:100] + b"\0\x89PNG")
        expect = "is not a text file"
    elif kind == "huge":
        with bad.open("wb") as f:  # sparse: no disk used
            f.truncate(MAX_LOG_BYTES + 1)
        expect = f"larger than a log may be ({MAX_LOG_BYTES} bytes)"
    elif kind == "long":  # within the bytes, beyond the ticks: refused before it is parsed
        bad.write_text("t\n" + "0\n" * 1_000_001)
        expect = "1000001 rows is more than an experiment may have (1000000 ticks)"
    else:
        expect = "the plant returned 42 (int), not the path of a log"
    fn = (lambda _p: 42) if kind == "number" else (lambda _p: bad)
    with pytest.raises(PlantError, match=r"^round 1: ") as e:
        active_tune(fn, MODEL, budget=1, output=tmp_path / "out", pdf=False, **SMALL)
    assert expect in str(e.value), e.value


def test_a_run_into_a_directory_holding_another_run_is_refused_or_replaced_whole(tmp_path):
    out = tmp_path / "out"
    active_tune(PLANT, MODEL, budget=2, seed=1, output=out, pdf=False, **SMALL)
    assert (out / "experiments" / "round_2.csv").is_file()
    before = (out / "summary.json").read_text()
    with pytest.raises(ActiveError, match=r"^output: .* holds another run \(tuned.yaml, summary"):
        active_tune(PLANT, MODEL, budget=1, output=out, pdf=False, **SMALL)
    assert (out / "summary.json").read_text() == before
    r = _cli(str(PLANT), out, "--budget", "1")
    assert r.returncode == 2 and "--output: " in r.stderr and "--overwrite" in r.stderr
    s = active_tune(PLANT, MODEL, budget=1, output=out, pdf=False, overwrite=True, **SMALL)
    # The old run's second round is gone: the directory holds the new run only.
    assert len(s["rounds"]) == 2
    assert sorted(p.name for p in (out / "experiments").iterdir()) == [
        "round_1.csv",
        "round_1.yaml",
    ]
    assert len(json.loads((out / "summary.json").read_text())["rounds"]) == 2


def _still_robot(experiment: Path, tmp_path: Path) -> Path:
    """A log in which the robot never moved (motors dead: encoders read zero, the pose is
    the start's plus noise)."""
    log = _log_of_round(tmp_path, experiment)
    lines = log.read_text().splitlines()
    names = lines[0].split(",")
    rows = np.array([[float(v) for v in x.split(",")] for x in lines[1:]])
    rng = np.random.default_rng(0)
    for c in ("ur_hat", "ul_hat"):
        rows[:, names.index(c)] = rng.normal(0, 0.5, len(rows))
    for c, s in (("meas_x", 0.01), ("meas_y", 0.01), ("meas_theta", 0.03)):
        rows[:, names.index(c)] = rng.normal(0, s, len(rows))
    out = tmp_path / "still.csv"
    np.savetxt(out, rows, delimiter=",", header=",".join(names), comments="", fmt="%.17g")
    return out


def test_a_model_the_logs_do_not_pin_down_is_not_deployed(tmp_path):
    from diffsim_env.active import UnidentifiedError

    plant = lambda p: _still_robot(p, tmp_path)  # noqa: E731
    out = tmp_path / "out"
    with pytest.raises(UnidentifiedError, match=r"^round 1: the identified model is not deployed"):
        active_tune(plant, MODEL, budget=1, output=out, pdf=False, **SMALL)
    s = json.loads((out / "summary.json").read_text())
    assert [r["round"] for r in s["rounds"]] == [0]
    assert s["refused"]["round"] == 1 and s["refused"]["parameters"]
    assert "round 0" in (out / "tuned.yaml").read_text().splitlines()[0]
    # Told to, it deploys (and the warnings stay in the round). A robot that stands still
    # is no robot of the model's either: its model check fails too, and is said.
    s = active_tune(
        plant,
        MODEL,
        budget=1,
        output=None,
        pdf=False,
        allow_unidentified=True,
        allow_mismatch=True,
        **SMALL,
    )
    assert s["rounds"][1]["warnings"]
    assert s["rounds"][1]["model_check"]["model_fits"] is False


def test_a_fit_that_did_not_converge_is_not_deployed_silently(tmp_path, monkeypatch):
    import diffsim_env.active as active_mod
    from diffsim_env.active import UnidentifiedError

    real = active_mod.identify
    monkeypatch.setattr(
        active_mod, "identify", lambda *a, **k: {**real(*a, **k), "converged": False}
    )
    with pytest.raises(UnidentifiedError, match=r"not deployed: the fit did not converge \("):
        active_tune(SimulatedPlant(PLANT), MODEL, budget=1, output=None, pdf=False, **SMALL)
    s = active_tune(
        SimulatedPlant(PLANT),
        MODEL,
        budget=1,
        output=None,
        pdf=False,
        allow_unidentified=True,
        **SMALL,
    )
    assert s["rounds"][1]["converged"] is False
    assert any("the fit did not converge in " in w for w in s["rounds"][1]["warnings"])


def test_intervals_stay_within_the_schemas_ranges(tmp_path):
    # A log of a robot that never moved: wheel_radius's interval reached below 1 mm, the
    # smallest wheel a robot may have, and was printed so. Not identifiable, it is not
    # deployed, and it needs no second warning.
    from diffsim_env._core import identify_parameter_ranges
    from diffsim_env.identify import identify, unidentified

    r = identify(MODEL, [_still_robot(MODEL, tmp_path)])
    ranges = dict(identify_parameter_ranges())
    for name, e in r["estimates"].items():
        if e["ci95"] is not None:
            lo, hi = ranges[name]
            assert lo <= e["ci95"][0] <= e["value"] <= e["ci95"][1] <= hi, (name, e)
    assert r["estimates"]["robot.wheel_radius"]["ci95"][0] == 0.001
    assert "robot.wheel_radius" in unidentified(r) and r["near_bound"] == []


def test_an_identified_interval_past_a_bound_is_said(tmp_path, monkeypatch):
    # An estimate the data pins down, near a bound no robot can have (slip 0.95 +- 0.03): its
    # interval is shown within the range and a warning says it was clipped there.
    import importlib

    ident = importlib.import_module("diffsim_env.identify")  # the module, not the function
    real = ident._core.identify

    def near(*a, **k):
        res = real(*a, **k)
        i = list(res["params"]).index("robot.slip")
        res["values"][i], res["std"][i] = 0.95, 0.03
        return res

    monkeypatch.setattr(ident._core, "identify", near)
    r = ident.identify(MODEL, [_log_of_round(tmp_path)])
    assert r["near_bound"] == ["robot.slip"]
    assert r["estimates"]["robot.slip"]["ci95"] == [pytest.approx(0.95 - 1.96 * 0.03), 0.999]
    assert any(
        w.startswith("robot.slip: its 95 % interval [0.8912, 1.0088] reaches past the bound 0.999")
        for w in r["warnings"]
    ), r["warnings"]


def test_the_cli_prints_why_it_refuses_to_deploy(tmp_path):
    # A plant whose motors are dead on whatever experiment it is given.
    script = tmp_path / "still_plant.py"
    script.write_text(
        f"#!{sys.executable}\n"
        "import sys\n"
        "from pathlib import Path\n"
        f"sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
        "from test_active import _still_robot\n"
        f"print(_still_robot(Path(sys.argv[1]), Path({str(tmp_path)!r})))\n"
    )
    script.chmod(0o755)
    r = _cli(str(script), tmp_path / "out", "--budget", "1")
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert lines[-1].startswith("diffsim active: error: round 1: the identified model is not")
    assert "--allow-unidentified" in lines[-1]
    assert lines[:-1] and all(x.startswith("warning: ") for x in lines[:-1]), lines


def test_summaries_are_strict_json(tmp_path):
    s = active_tune(PLANT, MODEL, budget=1, output=tmp_path, pdf=False, **SMALL)

    def refuse(c):
        raise ValueError(f"not strict JSON: {c}")

    json.loads((tmp_path / "summary.json").read_text(), parse_constant=refuse)
    assert s["rounds"][1]["at_bound"] == []


def test_outputs_get_the_mode_of_any_new_file(tmp_path):
    # They were written private (0600, mkstemp's mode): a driver running as another user could
    # not read its round_K.yaml. Now the umask decides, as for any file a program creates.
    old = os.umask(0o027)
    try:
        out = tmp_path / "out"
        active_tune(SimulatedPlant(PLANT), MODEL, budget=1, output=out, pdf=False, **SMALL)
    finally:
        os.umask(old)
    files = [p for p in out.rglob("*") if p.is_file()]
    assert files and {p.stat().st_mode & 0o777 for p in files} == {0o640}, files


def test_a_directory_another_run_is_writing_into_is_refused(tmp_path):
    # Two runs started together into one new directory passed the other-run check before
    # either had written anything, and mixed their files. A run holds the directory's lock
    # while it writes; here the test holds it, as a run in another process would.
    import fcntl

    from diffsim_env.active import LOCK_FILE

    out = tmp_path / "out"
    out.mkdir()
    with open(out / LOCK_FILE, "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        f.write("4242\n")
        f.flush()
        with pytest.raises(
            ActiveError, match=r"^output: .* is being written by another run \(pid 4242\)"
        ):
            active_tune(SimulatedPlant(PLANT), MODEL, budget=1, output=out, pdf=False, **SMALL)
    assert sorted(p.name for p in out.iterdir()) == [LOCK_FILE]
    # Released (its process ended), the directory is free; the lock file goes with the run.
    active_tune(SimulatedPlant(PLANT), MODEL, budget=1, output=out, pdf=False, **SMALL)
    assert LOCK_FILE not in [p.name for p in out.iterdir()]
    assert (out / "summary.json").is_file()


# Issue 33, point 2, items 1 and 2: --overwrite removes only the loop's own files and refuses
# another tool's directory; an error writing the final files never replaces the one that
# stopped the run, and summary.json says why it stopped.


def test_overwrite_removes_only_the_files_the_loop_wrote(tmp_path):
    out = tmp_path / "out"
    active_tune(PLANT, MODEL, budget=2, seed=1, output=out, pdf=False, **SMALL)
    exp = out / "experiments"
    (exp / "precious_log.csv").write_text("t\n0\n")  # the user's own
    (out / "notes.txt").write_text("mine\n")
    (exp / "round_2_robot.csv").write_text("t\n0\n")  # a plant command's log beside round 2
    (exp / "plant_calls.txt").write_text("a plant's own file\n")
    (out / ".summary.json.abcd1234.part").write_text("{")  # what a killed run leaves
    (exp / ".round_2.csv.abcd1234.part").write_text("t\n")
    s = active_tune(PLANT, MODEL, budget=1, output=out, pdf=False, overwrite=True, **SMALL)
    assert len(s["rounds"]) == 2
    assert sorted(p.name for p in exp.iterdir()) == [
        "plant_calls.txt",
        "precious_log.csv",
        "round_1.csv",
        "round_1.yaml",
    ]
    assert (exp / "precious_log.csv").read_text() == "t\n0\n"
    assert sorted(p.name for p in out.iterdir()) == [
        "experiments",
        "notes.txt",
        "rounds.csv",
        "summary.json",
        "tuned.yaml",
    ]


def _tune_outputs(out: Path) -> None:
    """What ``diffsim tune`` writes (its own tuned.yaml and summary.json)."""
    out.mkdir()
    (out / "tuned.yaml").write_text("# The problem with the gains found by `diffsim tune`\n")
    (out / "summary.json").write_text(json.dumps({"study": "s", "sampler": "tpe"}))
    (out / "trials.csv").write_text("number\n")
    (out / "convergence.pdf").write_bytes(b"%PDF")


@pytest.mark.parametrize(
    ("make", "why"),
    [
        (_tune_outputs, "its tuned.yaml is not one diffsim active wrote"),
        (
            lambda out: (out.mkdir(), (out / "summary.json").write_text("[1, 2]")),
            "its summary.json is not one diffsim active wrote",
        ),
        (
            lambda out: (out.mkdir(), (out / "rounds.csv").write_text("a,b\n")),
            "its rounds.csv is not one diffsim active wrote",
        ),
        (
            lambda out: (out.mkdir(), (out / "experiments").symlink_to(out.parent)),
            "experiments is a symbolic link",
        ),
        (
            lambda out: (out.mkdir(), (out / "active.pdf").write_bytes(b"%PDF")),
            "an active.pdf without the tuned.yaml or summary.json of its run",
        ),
    ],
)
def test_overwrite_refuses_a_directory_that_is_not_an_active_runs(tmp_path, make, why):
    out = tmp_path / "out"
    make(out)
    before = {p.name: p.is_symlink() or p.read_bytes() for p in out.iterdir()}
    with pytest.raises(ActiveError, match=r"^output: .* is not a diffsim active run's") as e:
        active_tune(PLANT, MODEL, budget=1, output=out, pdf=False, overwrite=True, **SMALL)
    assert why in str(e.value), e.value
    assert {p.name: p.is_symlink() or p.read_bytes() for p in out.iterdir()} == before


@pytest.mark.parametrize(
    ("output", "message"),
    [
        ("", "--output: is empty: give a directory"),
        ("/dev/null", "--output: /dev/null exists and is not a directory"),
        ("/dev/null/run", "--output: /dev/null/run: cannot create the directory: Not a direc"),
    ],
)
def test_bad_output_directories_name_the_flag(tmp_path, monkeypatch, capsys, output, message):
    from diffsim_env.cli import main

    monkeypatch.chdir(tmp_path)
    argv = ["active", "--plant", str(PLANT), "--problem", str(MODEL), "--output", output]
    assert main([*argv, "--budget", "1", "--candidates", "2", "--trials", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"diffsim active: error: {message}"), err
    assert list(tmp_path.iterdir()) == []  # nothing written into the working directory


class _Disk:
    """Fails every write of the loop's round files once ``full`` is set (a full disk)."""

    def __init__(self, monkeypatch):
        import diffsim_env.active as active_mod

        self.full = False
        real = active_mod._Loop.write_round_files

        def write(loop):
            if self.full:
                raise OSError(28, "No space left on device")
            real(loop)

        monkeypatch.setattr(active_mod._Loop, "write_round_files", write)


def _failing_plant(tmp_path, disk, at: int, exc: BaseException):
    hidden = SimulatedPlant(PLANT)
    calls = []

    def drive(experiment: Path) -> Path:
        calls.append(experiment)
        if len(calls) == at:
            disk.full = True
            raise exc
        return hidden(experiment, tmp_path / f"log_{len(calls)}.csv", len(calls))

    return drive


def test_a_full_disk_on_the_way_out_never_replaces_the_plants_error(tmp_path, monkeypatch):
    disk = _Disk(monkeypatch)
    out = tmp_path / "out"
    drive = _failing_plant(tmp_path, disk, 2, RuntimeError("motor driver lost"))
    with pytest.raises(PlantError, match=r"^round 2: the plant raised RuntimeError: motor") as e:
        active_tune(drive, MODEL, budget=3, output=out, pdf=False, **SMALL)
    assert e.value.__notes__ == [
        "the final files were not all written (OSError: [Errno 28] No space left on device); "
        f"{out} holds round 1's"
    ]
    # Round 1's files, whole.
    assert [r["round"] for r in json.loads((out / "summary.json").read_text())["rounds"]] == [0, 1]


@pytest.mark.parametrize("exc", [KeyboardInterrupt(), OSError(28, "No space left on device")])
def test_an_interrupt_or_an_error_in_a_round_wins_over_a_write_error(tmp_path, monkeypatch, exc):
    disk = _Disk(monkeypatch)
    out = tmp_path / "out"
    with pytest.raises(BaseException) as e:
        active_tune(
            _failing_plant(tmp_path, disk, 1, exc), MODEL, budget=2, output=out, pdf=False, **SMALL
        )
    # The interrupt itself; the plant's OSError as the round's PlantError.
    assert e.value is exc or (isinstance(e.value, PlantError) and e.value.__cause__ is exc)
    assert e.value.__notes__[-1].startswith("the final files were not all written (OSError: ")
    assert e.value.__notes__[-1].endswith(f"{out} holds round 0's")


def test_a_failed_run_says_why_it_stopped(tmp_path):
    out = tmp_path / "out"
    hidden = SimulatedPlant(PLANT)

    def drive(experiment: Path) -> Path:
        if experiment.name == "round_2.yaml":
            raise RuntimeError("motor driver lost")
        return hidden(experiment, tmp_path / "log.csv", 1)

    with pytest.raises(PlantError):
        active_tune(drive, MODEL, budget=3, output=out, pdf=False, **SMALL)
    s = json.loads((out / "summary.json").read_text())
    assert s["stopped"] == "round 2: the plant raised RuntimeError: motor driver lost"
    assert [r["round"] for r in s["rounds"]] == [0, 1]


def test_an_interrupt_while_the_pdf_is_written_is_what_the_summary_says(tmp_path, monkeypatch):
    import diffsim_env.viz.active as viz

    def interrupted(path, summary):
        raise KeyboardInterrupt

    monkeypatch.setattr(viz, "write_active_pdf", interrupted)
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        active_tune(PLANT, MODEL, budget=1, output=out, pdf=True, **SMALL)
    s = json.loads((out / "summary.json").read_text())
    assert s["stopped"] == "interrupted (Ctrl-C) (while the final files were written)"
    assert not (out / "active.pdf").exists()


def test_the_cli_reports_a_full_disk_in_a_round_with_its_round_and_the_rounds_kept(
    tmp_path, monkeypatch, capsys
):
    from diffsim_env.cli import main

    disk = _Disk(monkeypatch)

    def full(self, experiment, log, round_):
        disk.full = True
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(SimulatedPlant, "__call__", full)
    out = tmp_path / "out"
    argv = ["active", "--plant", str(PLANT), "--problem", str(MODEL), "--output", str(out)]
    small = ["--candidates", "3", "--realizations", "4", "--trials", "4", "--budget", "1"]
    assert main([*argv, *small]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"diffsim active: error: [Errno 28] No space left on device (the rounds before it are "
        f"in {out}) (in round 1; the final files were not all written (OSError: [Errno 28] No "
        f"space left on device); {out} holds round 0's)"
    ], err


def test_an_error_before_any_round_finished_does_not_claim_rounds_were_kept(
    tmp_path, monkeypatch, capsys
):
    import diffsim_env.active as active_mod
    from diffsim_env.cli import main

    def full(loop):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(active_mod._Loop, "write_round_files", full)
    out = tmp_path / "out"
    argv = ["active", "--plant", str(PLANT), "--problem", str(MODEL), "--output", str(out)]
    small = ["--candidates", "3", "--realizations", "4", "--trials", "4", "--budget", "1"]
    assert main([*argv, *small]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(
        "diffsim active: error: [Errno 28] No space left on device (no round was finished) "
        "(in round 0; the final files were not all written (OSError: [Errno 28] No space left "
        f"on device); {out} holds no round's)"
    ), err


def test_a_run_that_finished_in_the_window_before_the_lock_is_refused(tmp_path):
    # Two runs started together both find the directory free; the second to take the lock
    # must look again (the first has written its run there by then) and refuse.
    from diffsim_env.active import _claim_output, _locked_output

    out, _ = _claim_output(tmp_path / "out", overwrite=False)
    out.mkdir()
    (out / "summary.json").write_text("{}")  # the other run's, written in the window
    with pytest.raises(ActiveError, match="holds another run"), _locked_output(out, False):
        pass
    assert not (out / ".diffsim-active.lock").exists()

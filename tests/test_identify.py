"""Sensitivities, identification and experiment design from Python and the command line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import one_line_error

import diffsim_env
import diffsim_env as de
from diffsim_env import design
from diffsim_env.cli import main
from diffsim_env.identify import EXPERIMENT_COLUMNS, identify, read_log
from diffsim_env.logs import write_log_csv


def straight_line(base: str = "peer_default") -> de.Problem:
    d = de.load_problem(base).to_dict()
    d["planner"]["waypoints"] = [[0.5, 0.0], [1.0, 0.0]]
    d["goal"] = [2.0, 0.0, 0.0]
    return de.Problem.from_dict(d)


def moved(name: str, section: str, key: str, delta: float) -> de.Problem:
    d = de.load_problem(name).to_dict()
    d[section][key] += delta
    return de.Problem.from_dict(d)


def experiment_log(problem, seed: int) -> dict[str, np.ndarray]:
    sim = de.Simulator(problem, seed=seed)
    sim.run()
    return sim.log()


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Two experiments on the peer's setup, written as diffsim simulate writes them."""
    d = tmp_path_factory.mktemp("logs")
    paths = []
    for seed in (21, 22):
        path = d / f"exp{seed}.csv"
        write_log_csv(path, experiment_log("peer_default", seed))
        paths.append(path)
    return paths


# --- sensitivities ----------------------------------------------------------------------


def test_sensitivity_values_are_the_simulators_and_derivatives_match_differences():
    params = ["kx", "robot.wheel_radius", "estimator.noise_pos"]
    out = de.sensitivities("feasible", params, [4, 5], trajectories=True)
    assert out["metrics_jac"].shape == (2, 5, 3)
    assert out["poses_jac"].shape[0] == 2 and out["poses_jac"].shape[2:] == (3, 3)
    assert out["estimates_jac"].shape == out["poses_jac"].shape
    sim = de.Simulator("feasible", seed=4)
    sim.run()
    assert np.array_equal(out["estimates"][0, :, 0], sim.log()["est_x"])
    for i, seed in enumerate((4, 5)):
        m = de.Simulator("feasible", seed=seed).run()
        assert out["metrics"][i, 0] == m["tracking_cost"]
        assert out["metrics"][i, 3] == m["final_error"]
    # Central difference in the true wheel radius with common random numbers.
    h = 1e-4 * 0.016
    plus = de.Simulator(moved("feasible", "robot", "wheel_radius", h), seed=4).run()
    minus = de.Simulator(moved("feasible", "robot", "wheel_radius", -h), seed=4).run()
    fd = (plus["tracking_cost"] - minus["tracking_cost"]) / (2 * h)
    exact = out["metrics_jac"][0, 0, 1]
    assert abs(fd - exact) <= 1e-6 * abs(exact), (fd, exact)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"params": ["robot.mass"]}, "robot.mass"),
        ({"params": "kx"}, "params"),
        ({"params": ["kx"], "seeds": [[1, 2]]}, "seeds"),
        ({"params": ["kx"], "seeds": [-1]}, "seeds"),
        ({"params": ["kx"], "gains": [1, 2]}, "gains"),
        ({"params": ["kx", "kx"]}, "named twice"),
    ],
)
def test_sensitivity_bad_input_names_the_argument(kwargs, match):
    args = {"params": ["kx"], "seeds": [0], **kwargs}
    with pytest.raises((ValueError, TypeError), match=match):
        de.sensitivities("feasible", args["params"], args["seeds"], gains=args.get("gains"))


# --- identify ---------------------------------------------------------------------------


def test_identify_cli_writes_outputs_near_the_truth(logs, tmp_path, capsys):
    out = tmp_path / "id"
    rc = main(
        [
            "identify",
            str(logs[0]),
            "--problem",
            "peer_default",
            "--validate",
            str(logs[1]),
            "--output",
            str(out),
        ]
    )
    assert rc == 0
    assert {p.name for p in out.iterdir()} == {"identified.yaml", "summary.json", "identify.pdf"}
    s = json.loads((out / "summary.json").read_text())
    assert set(s) >= {"estimates", "fim", "loss", "validation_loss", "wall_seconds"}
    truth = {"robot.wheel_radius": 0.015, "robot.base_diameter": 0.09, "robot.time_constant": 0.1}
    for name, value in truth.items():
        e = s["estimates"][name]
        assert abs(e["value"] - value) < 4 * e["std"], (name, e)
        assert e["ci95"][0] < e["value"] < e["ci95"][1]
    assert np.asarray(s["fim"]).shape == (4, 4)
    for e in s["estimates"].values():
        assert 0.5 < e["robust_std"] / e["std"] < 2.0
    assert s["validation_loss"] is not None and s["wall_seconds"] > 0
    ident = de.load_problem(str(out / "identified.yaml")).to_dict()
    assert ident["robot"]["wheel_radius"] == pytest.approx(
        s["estimates"]["robot.wheel_radius"]["value"]
    )
    assert ident["estimator"]["base_diameter"] == pytest.approx(
        s["estimates"]["robot.base_diameter"]["value"]
    )
    assert (out / "identify.pdf").read_bytes()[:4] == b"%PDF"
    assert "robot.wheel_radius" in capsys.readouterr().out


def test_true_state_columns_are_never_read(logs, tmp_path):
    full = read_log(logs[0])
    only = tmp_path / "recorded.csv"
    np.savetxt(
        only,
        np.column_stack([full[c] for c in EXPERIMENT_COLUMNS]),
        delimiter=",",
        header=",".join(EXPERIMENT_COLUMNS),
        comments="",
        fmt="%.17g",
    )
    # And a copy whose true-state columns are garbage.
    garbled = dict(full)
    for c in ("x", "y", "theta", "ur", "ul", "v", "w", "ur_in", "ul_in", "est_x", "hat_post_x"):
        garbled[c] = np.full_like(full[c], 1e6)
    a = identify("peer_default", [logs[0]])
    b = identify("peer_default", [only])
    c = identify("peer_default", [garbled])
    assert a["values"] == b["values"] == c["values"]
    assert a["std"] == b["std"] == c["std"]


def test_the_robot_section_is_never_a_start_of_fitted_parameters(logs):
    """In a simulated experiment the problem's robot section is the hidden truth: garbling it
    (all but the wheel limit, a known actuator spec) must not change a default fit."""
    d = de.load_problem("peer_default").to_dict()
    d["robot"].update(
        wheel_radius=0.5, base_diameter=3.0, time_constant=2.0, slip_r=0.9, slip_l=0.9
    )
    a = identify("peer_default", [logs[0]])
    b = identify(de.Problem.from_dict(d), [logs[0]])
    assert a["values"] == b["values"] and a["std"] == b["std"]


def test_straight_line_warns_that_the_base_is_not_identifiable(tmp_path, capsys):
    path = tmp_path / "line.csv"
    write_log_csv(path, experiment_log(straight_line(), 3))
    line_yaml = tmp_path / "line.yaml"
    line_yaml.write_text(straight_line().to_yaml())
    rc = main(["identify", str(path), "--problem", str(line_yaml), "--output", str(tmp_path / "o")])
    assert rc == 0
    assert "warning: robot.base_diameter" in capsys.readouterr().err
    json.loads((tmp_path / "o" / "summary.json").read_text())
    res = identify(straight_line(), [experiment_log(straight_line(), 3)])
    assert any(w.startswith("robot.base_diameter") for w in res["warnings"]), res["warnings"]
    assert not any(w.startswith("robot.wheel_radius") for w in res["warnings"])
    full = identify("peer_default", [experiment_log("peer_default", 3)])
    assert not any(w.startswith("robot.base_diameter") for w in full["warnings"])


def test_bad_logs_exit_2_with_one_line(logs, tmp_path, capsys):
    full = read_log(logs[0])
    names = list(full)

    def write(name, cols):
        p = tmp_path / name
        np.savetxt(
            p,
            np.column_stack([cols[n] for n in cols]),
            delimiter=",",
            header=",".join(cols),
            comments="",
            fmt="%.17g",
        )
        return str(p)

    missing = write("missing.csv", {n: full[n] for n in names if n != "ur_hat"})
    one_line_error(
        capsys,
        ["identify", missing, "--problem", "peer_default", "--output", str(tmp_path / "o1")],
        "missing column",
        "ur_hat",
    )
    # Rows 10 ticks apart: more than MAX_GAP_TICKS (a log at another step within it is
    # resampled: tests/test_recorded_logs.py).
    slow = write("dt.csv", {**full, "t": full["t"] * 10})
    one_line_error(
        capsys,
        ["identify", slow, "--problem", "peer_default", "--output", str(tmp_path / "o2")],
        "come every 0.1 s (median), more than 5 ticks",
        "time_step",
    )
    nan = dict(full)
    nan["meas_y"] = full["meas_y"].copy()
    nan["meas_y"][10] = np.nan
    one_line_error(
        capsys,
        [
            "identify",
            write("nan.csv", nan),
            "--problem",
            "peer_default",
            "--output",
            str(tmp_path / "o3"),
        ],
        "row 11",
        "meas_y",
    )
    one_line_error(
        capsys,
        [
            "identify",
            str(logs[0]),
            "--problem",
            "peer_default",
            "--params",
            "robot.mass",
            "--output",
            str(tmp_path / "o4"),
        ],
        "robot.mass",
    )
    one_line_error(
        capsys,
        [
            "identify",
            str(tmp_path / "nope.csv"),
            "--problem",
            "peer_default",
            "--output",
            str(tmp_path / "o5"),
        ],
        "nope.csv",
    )
    for i in range(1, 6):
        assert not (tmp_path / f"o{i}").exists() or not any((tmp_path / f"o{i}").iterdir())


def test_a_single_log_must_come_in_a_list(logs):
    with pytest.raises(TypeError, match="logs: expected a list"):
        identify("peer_default", str(logs[0]))


def test_dead_reckoning_logs_are_refused():
    with pytest.raises(ValueError, match=r"estimator\.type is dr"):
        identify("dead_reckoning", [experiment_log("dead_reckoning", 0)])


def test_problems_without_measurements_or_with_randomization_are_refused():
    with pytest.raises(ValueError, match="randomize"):
        identify("random_tracks", [experiment_log("feasible", 0)])
    with pytest.raises(ValueError, match=r"candidates\[1\].*estimator\.type is dr"):
        design.rank("peer_default", ["peer_default", "dead_reckoning"])
    with pytest.raises(ValueError, match="named twice"):
        design.rank("peer_default", ["peer_default"] * 2, params=["robot.slip", "robot.slip_r"])


def test_design_bad_arguments_are_named():
    with pytest.raises(ValueError, match="realizations"):
        design.rank("random_tracks", 4, realizations=0)
    with pytest.raises(ValueError, match="criterion"):
        design.rank("random_tracks", 4, criterion="Z")
    with pytest.raises(ValueError, match="candidates"):
        design.rank("random_tracks", 1)
    # The candidates' seeds seed .. seed + N - 1 must fit (it was an internal OverflowError).
    with pytest.raises(ValueError, match=r"^seed: must be at most 2\*\*64 - candidates \(4\)"):
        design.rank("random_tracks", 4, seed=2**64 - 1)


def test_trajectory_size_is_capped():
    with pytest.raises(ValueError, match="trajectories"):
        de.sensitivities(
            "feasible", list(de.sensitivity.PARAMETERS), np.arange(3000), trajectories=True
        )


# --- design -----------------------------------------------------------------------------


def test_design_flags_a_straight_line_and_ranks_it_last(tmp_path):
    res = design.rank("peer_default", [straight_line(), "peer_default"])
    assert res["order"] == [1, 0]
    assert any(w.startswith("robot.base_diameter") for w in res["warnings"][0])
    assert res["warnings"][1] == [] or not any(
        w.startswith("robot.base_diameter") for w in res["warnings"][1]
    )


def test_design_cli_writes_the_best_track(tmp_path, capsys):
    out = tmp_path / "design"
    rc = main(["design", "--problem", "random_tracks", "--candidates", "6", "--output", str(out)])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    scores = [r["score"] for r in s["ranking"]]
    assert scores == sorted(scores, reverse=True) and len(scores) == 6
    best = de.load_problem(str(out / "best.yaml"))
    assert not best.randomized
    assert best.to_dict()["robot"] == de.load_problem("random_tracks").to_dict()["robot"]
    one_line_error(
        capsys,
        ["design", "--problem", "peer_default", "--output", str(tmp_path / "d2")],
        "randomize",
    )


# ---- issue 26: estimates held to the schema's range --------------------------------------


DATA = Path(__file__).parent / "data"


def _weak_motor_log(seed: int = 1) -> tuple:
    """The active loop's model, on a robot whose motors deliver a third of what they are
    commanded (the commands logged are three times what drove it): no slip in [0, 1)
    explains that."""
    model = diffsim_env.load_problem(DATA / "active_model.yaml")
    sim = diffsim_env.Simulator(model, seed=seed)
    sim.run()
    log = sim.log()
    for c in ("ur_cmd", "ul_cmd"):
        log[c] = 3.0 * log[c]
    return model, log


def test_an_estimate_beyond_the_schema_range_is_held_at_the_bound_and_reported():
    model, log = _weak_motor_log()
    res = identify(model, [log])
    slip = res["estimates"]["robot.slip"]["value"]
    assert slip <= 0.999 and "robot.slip" in res["at_bound"], (slip, res["at_bound"])
    assert any(w.startswith("robot.slip: held at 0.999") for w in res["warnings"])
    for name, e in res["estimates"].items():
        lo, hi = dict(diffsim_env._core.identify_parameter_ranges())[name]
        assert lo <= e["value"] <= hi, (name, e)
    # The identified problem is a valid robot (it used to fail on robot.slip_r).
    from diffsim_env.identify import identified_problem, unidentified

    identified_problem(model, res)
    assert "robot.slip" in unidentified(res)


def test_the_identify_command_says_on_its_summary_line_what_is_at_a_bound(tmp_path, capsys):
    _, log = _weak_motor_log()
    path = tmp_path / "weak.csv"
    write_log_csv(path, log)
    out = tmp_path / "out"
    code = main(
        ["identify", str(path), "--problem", str(DATA / "active_model.yaml"), "--output", str(out)]
    )
    stdout, stderr = capsys.readouterr()
    assert code == 0
    summary = next(x for x in stdout.splitlines() if x.startswith("loss "))
    assert (
        "held at a bound of its range: robot.slip" in summary and "warning(s) on stderr" in summary
    )
    assert "warning: robot.slip: held at 0.999" in stderr

    def refuse(c):
        raise ValueError(f"not strict JSON: {c}")

    s = json.loads((out / "summary.json").read_text(), parse_constant=refuse)
    assert s["at_bound"] == ["robot.slip"]


def test_noisier_sensors_than_assumed_with_the_default_parameters_are_at_a_bound():
    # The second case: a long clean log of the noisier-sensor robot, identified with
    # the default four parameters (noise held at the data sheet's): the slip used to come out
    # at 8.8. It is held at the bound and reported; with the noise fitted it is right.
    model = diffsim_env.load_problem(DATA / "active_model.yaml")
    d = diffsim_env.load_problem(DATA / "active_noisy_plant.yaml").to_dict()
    d["sim_time"] = 100.0
    sim = diffsim_env.Simulator(d, seed=1)
    sim.run()
    res = identify(model, [sim.log()])
    assert res["at_bound"] == ["robot.slip"]
    assert res["estimates"]["robot.slip"]["value"] <= 0.999
    from diffsim_env.identify import DEFAULT_PARAMETERS, NOISE_PARAMETERS

    full = identify(model, [sim.log()], [*DEFAULT_PARAMETERS, *NOISE_PARAMETERS])
    assert full["at_bound"] == [] and full["estimates"]["robot.slip"]["value"] < 0.5


def test_the_identify_command_profiles_an_actuation_delay(tmp_path, capsys):
    """A robot whose commands arrive 4 ticks (40 ms) late, identified with
    ``robot.delay_ticks`` among the parameters: the profile's best is 4, reported with its
    log-likelihood per candidate and no Fisher std, and written to identified.yaml."""
    d = de.load_problem("peer_default").to_dict()
    d["robot"]["delay_ticks"] = 4
    path = tmp_path / "late.csv"
    write_log_csv(path, experiment_log(de.Problem.from_dict(d), 21))
    out = tmp_path / "id"
    params = ["robot.wheel_radius", "robot.base_diameter", "robot.time_constant", "robot.slip"]
    argv = ["identify", str(path), "--problem", "peer_default", "--output", str(out)]
    rc = main([*argv, "--params", *params, "robot.delay_ticks", "--max-delay", "5"])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["delay_ticks"] == 4 and s["delay_fitted"] is True
    e = s["estimates"]["robot.delay_ticks"]
    assert e["value"] == 4 and e["std"] is None and e["ci95"] is None
    profile = s["delay_profile"]
    assert [c["ticks"] for c in profile] == list(range(6))
    assert max(profile, key=lambda c: c["log_likelihood"])["ticks"] == 4
    assert s["params"] == params and np.asarray(s["fim"]).shape == (4, 4)
    assert abs(s["estimates"]["robot.time_constant"]["value"] - 0.1) < 0.01
    assert de.load_problem(str(out / "identified.yaml")).to_dict()["robot"]["delay_ticks"] == 4
    assert "profiled" in capsys.readouterr().out
    # Past the schema's range, the flag is named.
    rc = main([*argv, "--params", "robot.wheel_radius", "robot.delay_ticks", "--max-delay", "11"])
    assert rc == 2
    assert "--max-delay" in capsys.readouterr().err


def test_a_ringing_motor_is_identified_with_its_damping(tmp_path, capsys):
    """The stand-in robot (written apart from diffsim) with a second-order motor, damping 0.4
    and natural frequency 1 / 0.08 s: with ``robot.motor_damping`` among the parameters the
    CLI recovers the damping and the time constant within a few percent and the radius and
    base as a first-order robot's; the first-order model misreads the ringing as slip at the
    top of its range. The damping is written to identified.yaml."""
    from diffsim_env.plants.example import drive

    tau, zeta = 0.08, 0.4
    log = tmp_path / "ringing.csv"
    drive("peer_default", log, seed=5, motor=(1.0 / (2.0 * np.pi * tau), zeta))
    capsys.readouterr()
    truth = de.load_problem("peer_default").to_dict()["robot"]
    assert truth.get("motor_damping") is None
    out = tmp_path / "id"
    params = ["robot.wheel_radius", "robot.base_diameter", "robot.time_constant", "robot.slip"]
    argv = ["identify", str(log), "--problem", "peer_default", "--output", str(out)]
    assert main([*argv, "--params", *params, "robot.motor_damping"]) == 0
    s = json.loads((out / "summary.json").read_text())
    est = {n: e["value"] for n, e in s["estimates"].items()}
    assert s["converged"] and s["at_bound"] == []
    assert s["motor_damping"] == est["robot.motor_damping"]
    assert abs(est["robot.motor_damping"] / zeta - 1) < 0.03, est
    assert abs(est["robot.time_constant"] / tau - 1) < 0.03, est
    assert abs(est["robot.wheel_radius"] / truth["wheel_radius"] - 1) < 0.02, est
    assert abs(est["robot.base_diameter"] / truth["base_diameter"] - 1) < 0.03, est
    assert abs(est["robot.slip"] - truth["slip_r"]) < 0.05, est
    assert np.asarray(s["fim"]).shape == (5, 5)
    robot = de.load_problem(str(out / "identified.yaml")).to_dict()["robot"]
    assert robot["motor_damping"] == pytest.approx(est["robot.motor_damping"], rel=1e-6)
    # Today's model of the same log: first order, the ringing read as slip.
    four = identify("peer_default", [log], params)
    assert four["motor_damping"] is None
    assert four["estimates"]["robot.slip"]["value"] > 0.5, four["estimates"]
    assert abs(four["estimates"]["robot.time_constant"]["value"] / tau - 1) > 0.3


# Issue 33, point 2 (item 4): how a log's text is read. Only EXPERIMENT_COLUMNS are parsed;
# each irregularity has its documented handling (docs/plant.md, "The log file") or one error
# naming the file and the row (from 1, the header not counted).
_HEADER = ",".join(EXPERIMENT_COLUMNS)
_ROW = "0,1,2,3,4,5,6,7"
_ROW2 = "0.01,1,2,3,4,5,6,7"


@pytest.mark.parametrize(
    ("text", "t"),
    [
        ("\ufeff" + _HEADER + "\n" + _ROW + "\n", [0.0]),  # a byte-order mark is skipped
        (_HEADER + ",note\n" + _ROW + ",left # not a number\n", [0.0]),  # never read
        (_HEADER + "\r" + _ROW + "\r" + _ROW2 + "\r", [0.0, 0.01]),  # CR-only line ends
        (_HEADER + "\r\n" + _ROW + "\r\n" + _ROW2, [0.0, 0.01]),  # CRLF, no final one
        (_HEADER + "\n" + _ROW + "\n\n  \n", [0.0]),  # blank lines at the end
    ],
)
def test_a_log_is_read_with_its_documented_handling(tmp_path, text, t):
    log = tmp_path / "log.csv"
    log.write_text(text, newline="")
    got = read_log(log, EXPERIMENT_COLUMNS)
    assert list(got) == list(EXPERIMENT_COLUMNS)
    assert got["t"].tolist() == t and got["meas_theta"].tolist() == [7.0] * len(t)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (_HEADER + "\n0,1,,3,4,5,6,7\n", "row 1, column ul_cmd: an empty cell"),
        (_HEADER + "\n" + _ROW + "\n0,1,2#,3,4,5,6,7\n", "row 2, column ul_cmd: '2#' is not a"),
        (_HEADER + "\n" + _ROW + "\n \t\n" + _ROW2 + "\n", "row 2 is empty (a blank line"),
        (_HEADER + "\n" + _ROW + "\n" + _ROW + "," * 100_000 + "\n", "row 2 has 100008 cells"),
        (",".join(f"c{i}" for i in range(513)) + "\n", "the header has 513 columns, more than"),
    ],
)
def test_a_malformed_log_is_one_error_naming_the_file_and_the_row(tmp_path, text, message):
    from diffsim_env.identify import MAX_LOG_COLUMNS, LogError

    assert MAX_LOG_COLUMNS == 512
    log = tmp_path / "log.csv"
    log.write_text(text, newline="")
    with pytest.raises(LogError) as e:
        read_log(log, EXPERIMENT_COLUMNS)
    assert str(e.value).startswith(f"{log}: "), e.value
    assert message in str(e.value), e.value
    assert "\n" not in str(e.value)


def test_a_log_row_of_millions_of_columns_is_refused_before_it_is_parsed(tmp_path):
    import tracemalloc

    from diffsim_env.identify import LogError

    log = tmp_path / "wide.csv"
    log.write_text(_HEADER + "\n" + _ROW + "," * 4_000_000 + "\n")
    tracemalloc.start()
    try:
        with pytest.raises(LogError, match="row 1 has 4000008 cells under 8 column names"):
            read_log(log, EXPERIMENT_COLUMNS)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 100 << 20, peak  # the text and its lines, never a parse of the row

"""Model-predictive control from Python: the schema, every place a controller runs, pickling,
refusals with a clear error, and tuning MPC's weights."""

from __future__ import annotations

import copy
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from conftest import run_cli

import diffsim_env
from diffsim_env import Simulator, batch_rollout, load_problem

MPC = load_problem("random_tracks_mpc")


def mpc_problem(name: str = "feasible", **mpc) -> diffsim_env.Problem:
    d = load_problem(name).to_dict()
    d["controller"]["type"] = "mpc"
    if mpc:
        d["controller"]["mpc"] = mpc
    return load_problem(d)


def assert_residual_env_pickles(problem, steps: int) -> None:
    """A residual env of ``problem`` pickled after ``steps`` random steps continues bit for
    bit."""
    env = gym.make("diffsim_env:DiffDriveWheels-v0", problem=problem, residual=True)
    env.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(steps):
        env.step(rng.uniform(-1, 1, 2).astype(np.float32))
    twin = pickle.loads(pickle.dumps(env))
    for _ in range(100):
        act = rng.uniform(-1, 1, 2).astype(np.float32)
        o1, r1, *_ = env.step(act)
        o2, r2, *_ = twin.step(act)
        assert np.array_equal(o1, o2) and r1 == r2


def test_the_schema_round_trips_and_defaults():
    p = mpc_problem()
    assert p.controller_type == "mpc" and p.mpc_weights == [1.0, 1.0, 0.001, 0.001]
    assert load_problem("feasible").controller_type == "geometric"
    assert load_problem("feasible").mpc_weights is None
    # The geometric law writes no type (files of before stay byte for byte the same).
    assert "type" not in load_problem("feasible").to_dict()["controller"]
    assert load_problem(p.to_dict()) == p and Problem_from_yaml(p.to_yaml()) == p
    q = p.with_mpc_weights([2, 0.5, 0.1, 0.01])
    assert q.mpc_weights == [2, 0.5, 0.1, 0.01] and q != p


def Problem_from_yaml(text: str) -> diffsim_env.Problem:  # noqa: N802 - reads as the class
    return diffsim_env.Problem.from_yaml(text)


@pytest.mark.parametrize(
    ("mpc", "message"),
    [
        ({"horizon": 0}, r"controller.mpc.horizon: must be in \[1, 200\] ticks, got 0"),
        ({"horizon": 1.5}, r"controller.mpc.horizon"),
        ({"effort": -1}, r"controller.mpc.effort"),
        ({"effort": 0, "rate": 0}, r"controller.mpc.effort: effort and rate weights are both 0"),
        ({"max_iterations": 0}, r"controller.mpc.max_iterations"),
        ({"tolerance": 0}, r"controller.mpc.tolerance"),
        ({"speed": 1}, r"controller.mpc.*unknown"),
    ],
)
def test_bad_mpc_settings_name_their_field(mpc, message):
    with pytest.raises((ValueError, TypeError), match=message):
        mpc_problem(**mpc)


def test_mpc_settings_under_the_geometric_law_are_refused():
    d = load_problem("feasible").to_dict()
    d["controller"]["mpc"] = {"horizon": 10}
    with pytest.raises(ValueError, match=r"controller\.mpc: only with controller\.type: mpc"):
        load_problem(d)
    with pytest.raises(ValueError, match="mpc_weights: the problem's controller is not MPC"):
        load_problem("feasible").with_mpc_weights([1, 1, 1, 1])
    # A convenience for with_knobs: the generic path's errors, named mpc_weights.
    with pytest.raises(
        ValueError, match=r"mpc_weights: needs 4 values \(position, heading, effort, rate\), got 3"
    ):
        MPC.with_mpc_weights([1, 1, 1])
    with pytest.raises(ValueError, match=r"mpc_weights\.position"):
        MPC.with_mpc_weights([float("nan"), 1, 1, 1])


def test_batch_rollout_runs_the_problems_own_controller_in_parallel():
    seeds = np.arange(9_100_000_000, 9_100_000_016)
    out = batch_rollout(MPC, None, seeds)
    assert out["tracking_cost"].shape == (1, 16) and out["mpc_fallbacks"].dtype == np.int64
    for j in (0, 7):
        m = Simulator(MPC, seed=int(seeds[j])).run()
        assert out["tracking_cost"][0, j] == m["tracking_cost"]
        assert out["mpc_fallbacks"][0, j] == m["mpc_fallbacks"] == 0
    geometric = batch_rollout("random_tracks", None, seeds)
    assert geometric["mpc_fallbacks"].sum() == 0
    assert out["tracking_cost"].mean() < 0.5 * geometric["tracking_cost"].mean()


def test_knob_rows_of_weights_run_as_one_batch_equal_to_each_rows_own_problem():
    # 17 seeds: the engine's chunks of 16 episodes straddle the rows.
    seeds = np.arange(9_150_000_000, 9_150_000_017)
    w = MPC.knobs["values"]
    rows = [w, [2 * w[0], 0.5 * w[1], w[2], 10 * w[3]], [w[0], 3 * w[1], 4 * w[2], w[3]]]
    out = batch_rollout(MPC, rows, seeds)
    assert out["tracking_cost"].shape == (3, 17)
    for m, row in enumerate(rows):
        own = batch_rollout(MPC.with_knobs(row), None, seeds)
        for name in out:
            assert np.array_equal(out[name][m], own[name][0]), (name, m)
    for m, j in ((1, 0), (2, 16)):
        expect = Simulator(MPC.with_knobs(rows[m]), seed=int(seeds[j])).run()
        assert out["tracking_cost"][m, j] == expect["tracking_cost"]
    # The weights reached the law, and the first row (MPC's own weights) is the problem itself.
    assert not np.array_equal(out["tracking_cost"][0], out["tracking_cost"][1])
    assert np.array_equal(
        out["tracking_cost"][0], batch_rollout(MPC, None, seeds)["tracking_cost"][0]
    )
    # One row as a 1-D array.
    one = batch_rollout(MPC, rows[1], seeds[:2])
    assert np.array_equal(one["tracking_cost"][0], out["tracking_cost"][1, :2])


def test_gain_rows_of_an_mpc_problem_keep_setting_its_fallback_gains():
    seeds = np.arange(9_160_000_000, 9_160_000_004)
    g = np.array(MPC.gains)
    out = batch_rollout(MPC, gains=[g, 0.5 * g], seeds=seeds)
    for m, row in enumerate([g, 0.5 * g]):
        for j, s in enumerate(seeds):
            expect = Simulator(MPC.with_gains(list(row)), seed=int(s)).run()
            assert out["tracking_cost"][m, j] == expect["tracking_cost"]
            assert out["mpc_fallbacks"][m, j] == expect["mpc_fallbacks"]


@pytest.mark.parametrize(
    ("kw", "error", "match"),
    [
        (
            {"knobs": np.ones((3, 7))},
            ValueError,
            r"^knobs\[0\]: needs 4 values \(position, heading, effort, rate\), got 7$",
        ),
        ({"knobs": [[1, 1, 1, 1], [1, np.nan, 1, 1]]}, ValueError, r"knobs\[1\]\.heading"),
        ({"knobs": [[1, 1, 0, 0]]}, ValueError, r"knobs\[0\]\.effort: effort and rate"),
        ({"knobs": np.ones((1, 1, 4))}, ValueError, r"knobs: expected shape \(M, 4\)"),
        ({"gains": np.ones((1, 4))}, ValueError, r"gains: expected shape \(M, 7\)"),
        ({"gains": -np.ones((1, 7))}, ValueError, r"gains\[0\]\.kx: must be >= 0"),
        ({"knobs": np.ones((1, 4)), "gains": np.ones((1, 7))}, TypeError, "not both"),
    ],
)
def test_bad_knob_rows_name_the_argument(kw, error, match):
    with pytest.raises(error, match=match):
        batch_rollout(MPC, seeds=[1], **kw)


def test_the_residual_env_adds_its_action_to_mpcs_command():
    env = gym.make("diffsim_env:DiffDriveWheels-v0", problem=MPC, residual=True)
    obs, _ = env.reset(seed=11)
    sim = Simulator(MPC, seed=11)
    rewards = []
    while True:
        obs, r, term, trunc, info = env.step(np.zeros(2, np.float32))
        rewards.append(r)
        if term or trunc:
            break
    m = sim.run()
    assert info["tracking_cost"] == m["tracking_cost"] and info["mpc_fallbacks"] == 0
    # The observation's last two columns are MPC's next command (scaled).
    env.reset(seed=11)
    sim = Simulator(MPC, seed=11)
    rec = sim.tick()
    obs, *_ = env.step(np.zeros(2, np.float32))
    nxt = sim.tick()
    umax = MPC.max_wheel_speed
    assert obs[-2:] == pytest.approx([nxt["ur_cmd"] / umax, nxt["ul_cmd"] / umax], abs=1e-6)
    assert rec["k"] == 0
    # A non-zero action moves the command.
    env.reset(seed=11)
    a = env.step(np.full(2, 0.5, np.float32))
    b_env = gym.make("diffsim_env:DiffDriveWheels-v0", problem=MPC, residual=True)
    b_env.reset(seed=11)
    b = b_env.step(np.zeros(2, np.float32))
    assert a[1] != b[1]


def test_the_gains_env_and_sensitivities_refuse_an_mpc_problem():
    with pytest.raises(ValueError, match=r"its controller is MPC .* DiffDriveWheels-v0"):
        gym.make("diffsim_env:DiffDriveGains-v0", problem=MPC)
    with pytest.raises(ValueError, match="its controller is MPC"):
        diffsim_env.DiffDriveVectorEnv("DiffDriveGains-v0", num_envs=2, problem=MPC)
    with pytest.raises(ValueError, match="sensitivities differentiate the geometric law only"):
        diffsim_env.sensitivities(mpc_problem(), ["kx"], seeds=[0])


def test_simulator_and_env_pickle_mid_episode_bit_for_bit():
    sim = Simulator(MPC, seed=5)
    for _ in range(123):
        sim.tick()
    clone = pickle.loads(pickle.dumps(sim))
    deep = copy.deepcopy(sim)
    for _ in range(200):
        a, b, c = sim.tick(), clone.tick(), deep.tick()
        assert a == b == c
    assert_residual_env_pickles(MPC, steps=40)


def test_a_starved_solver_falls_back_and_the_metrics_say_so():
    p = mpc_problem("empty", max_iterations=1, tolerance=1e-12)
    m = Simulator(p, seed=0).run()
    assert 0 < m["mpc_fallbacks"] <= m["ticks"]
    env = gym.make("diffsim_env:DiffDriveWheels-v0", problem=p, residual=True)
    env.reset(seed=0)
    info = {}
    for _ in range(10_000):
        _, _, term, trunc, info = env.step(np.zeros(2, np.float32))
        if term or trunc:
            break
    assert info["mpc_fallbacks"] == m["mpc_fallbacks"]


def test_evaluate_says_where_mpc_fell_back():
    # A figure whose meaning the fallbacks change says so on its line of evaluate's table.
    from diffsim_env.evaluate import run_static, summarize, table

    p = mpc_problem("empty", max_iterations=1, tolerance=1e-12)
    starved = p.to_dict()["controller"]
    r = run_static(p, {"starved": starved}, np.arange(2, dtype=np.uint64))
    s = summarize(r["starved"])
    assert s["mpc_fallbacks"] == int(r["starved"]["mpc_fallbacks"].sum()) > 0
    assert s["mpc_fallback_tasks"] == 2
    res = {
        "problem": "empty",
        "episodes": 2,
        "policy": summarize(r["starved"]),
        "default": {**s, "controller": starved},
        "difference": {
            "tracking_cost_policy_minus_default": {"mean": 0.0, "ci95": [0.0, 0.0]},
            "relative_change": 0.0,
            "median_relative_change": 0.0,
            "policy_better_fraction": 0.0,
            "significant": False,
        },
    }
    rows = table(res).splitlines()
    want = f"(MPC fell back to the geometric law on {s['mpc_fallbacks']} ticks of 2 tasks)"
    assert rows[2].startswith(f"| policy {want} |") and want in rows[3], rows
    assert "fell back" not in table({**res, "policy": {**s, "mpc_fallbacks": 0}}).splitlines()[2]


def test_tune_tunes_mpcs_weights(tmp_path):
    pytest.importorskip("optuna")
    from diffsim_env.tune import tune

    s = tune(
        mpc_problem(),
        trials=6,
        realizations=4,
        heldout_seeds=8,
        output=tmp_path,
        progress=False,
    )
    assert s["controller"] == "mpc" and s["tuned"] == ["position", "heading", "effort", "rate"]
    assert len(s["tuned_mpc_weights"]) == 4 and "tuned_gains" not in s
    tuned = load_problem(tmp_path / "tuned.yaml")
    assert tuned.controller_type == "mpc"
    assert tuned.mpc_weights == pytest.approx(s["tuned_mpc_weights"])
    # The tuned weights are no worse than the given ones on the training seeds (the given
    # weights are the first trial).
    assert s["training_cost"]["tuned"] <= s["training_cost"]["given"]
    header = (tmp_path / "trials.csv").read_text().splitlines()[0]
    assert "position" in header and "kx" not in header


def test_mpc_is_a_default_baseline_of_its_family():
    from diffsim_env.evaluate import default_baselines, label, run_static

    assert default_baselines("random_tracks") == ["random_tracks_tuned", "random_tracks_mpc"]
    assert default_baselines("random_tracks_tuned") == ["random_tracks", "random_tracks_mpc"]
    assert default_baselines("random_tracks_mpc") == ["random_tracks", "random_tracks_tuned"]
    assert default_baselines("feasible") == []
    # Each static controller runs on the tasks of the problem it is evaluated on.
    from diffsim_env.evaluate import baseline_controller

    p = load_problem("random_tracks_tuned")
    controllers = {
        "tuned": p.to_dict()["controller"],
        "mpc": baseline_controller("random_tracks_mpc"),
        "given": load_problem("random_tracks").to_dict()["controller"],
    }
    # A baseline carries its filter's process noise (tuned with it), not the task's.
    est = MPC.to_dict()["estimator"]
    assert controllers["mpc"]["filter"] == {
        "proc_pos_std": est["proc_pos_std"],
        "proc_theta_std": est["proc_theta_std"],
    }
    assert est["proc_theta_std"] != p.to_dict()["estimator"]["proc_theta_std"]
    seeds = np.arange(9_200_000_000, 9_200_000_006)
    runs = run_static(p, controllers, seeds)
    assert list(runs) == ["tuned", "mpc", "given"]
    assert np.array_equal(
        runs["mpc"]["tracking_cost"], batch_rollout(MPC, None, seeds)["tracking_cost"][0]
    )
    assert np.array_equal(
        runs["given"]["tracking_cost"],
        batch_rollout("random_tracks", None, seeds)["tracking_cost"][0],
    )
    assert label("random_tracks_mpc", controllers["mpc"]) == "random_tracks_mpc mpc"


def test_simulate_draws_mpcs_predicted_horizon(tmp_path):
    pypdf = pytest.importorskip("pypdf")
    from diffsim_env.viz.report import MPC_PAGE, SIMULATION_PAGES

    args = ("--problem", "random_tracks_mpc", "--seed", "4", "--output", "m")
    out = run_cli("simulate", *args, "--out-dir", str(tmp_path))
    assert out.returncode == 0, out.stderr
    pages = pypdf.PdfReader(tmp_path / "visualize/m.pdf").pages
    assert len(pages) == len(SIMULATION_PAGES) + 1
    assert MPC_PAGE in pages[-1].extract_text() and MPC_PAGE in pages[0].extract_text()
    # The prediction the page draws: N poses from the estimate forward, near the reference.
    sim = Simulator(MPC, seed=4)
    for _ in range(100):
        sim.tick()
    pred = sim.mpc_prediction
    assert pred.shape == (20, 3)
    ref = MPC.episode(4).reference()
    assert np.hypot(pred[-1, 0] - ref["x"][120], pred[-1, 1] - ref["y"][120]) < 0.05
    assert Simulator("feasible", seed=0).mpc_prediction.shape == (0, 3)


def test_identify_then_tune_with_mpc(tmp_path):
    pytest.importorskip("optuna")
    from diffsim_env.identify import identified_problem, identify
    from diffsim_env.tune import tune

    # The experiments run MPC on a robot whose radius is 4% larger than the model's (the
    # peer's setup: its model and robot sections differ in the other parameters too).
    d = mpc_problem("peer_default").to_dict()
    model_r = d["estimator"]["wheel_radius"]
    d["robot"]["wheel_radius"] = 1.04 * model_r
    plant = load_problem(d)
    logs = []
    for seed in (31, 32):
        sim = Simulator(plant, seed=seed)
        sim.run()
        logs.append(sim.log())
    res = identify(plant, logs)  # radius, base, motor lag and slip
    r = res["estimates"]["robot.wheel_radius"]["value"]
    assert abs(r - 1.04 * model_r) < abs(model_r - 1.04 * model_r) / 4, r
    # MPC's model is the estimator's: the identified problem predicts with the identified radius.
    ident = identified_problem(plant, res)
    assert ident.controller_type == "mpc"
    assert ident.to_dict()["estimator"]["wheel_radius"] == pytest.approx(r)
    s = tune(ident, trials=5, realizations=4, heldout_seeds=8, output=tmp_path, progress=False)
    assert s["controller"] == "mpc" and load_problem(tmp_path / "tuned.yaml").mpc_weights == (
        pytest.approx(s["tuned_mpc_weights"])
    )


#: The plain law (``random_tracks_mpc`` before its best variant replaced it).
PLAIN = load_problem(Path(__file__).parent / "data" / "random_tracks_mpc_plain.yaml")


def mpc_variant(**mpc) -> diffsim_env.Problem:
    """The plain law with these variant settings in its MPC section."""
    d = PLAIN.to_dict()
    d["controller"]["mpc"].update(mpc)
    return load_problem(d)


CASCADE = mpc_variant(inner="pi", resolve_every=2)


@pytest.mark.parametrize(
    ("mpc", "message"),
    [
        ({"inner": "pid"}, r"controller.mpc.*pid"),
        ({"terminal": "lqr"}, r"controller.mpc.*lqr"),
        ({"resolve_every": 0}, r"controller.mpc.resolve_every: must be in \[1, horizon = 20\]"),
        ({"resolve_every": 21}, r"controller.mpc.resolve_every"),
        ({"block": 3}, r"controller.mpc.block: must divide the horizon \(20 ticks\)"),
        ({"along": -1}, r"controller.mpc.along"),
    ],
)
def test_bad_variant_settings_name_their_field(mpc, message):
    with pytest.raises((ValueError, TypeError), match=message):
        mpc_variant(**mpc)


def test_a_variant_round_trips_and_its_knobs_reach_the_cascades_pi_gains():
    p = mpc_variant(inner="pi", along=3.0, terminal="riccati", block=2, resolve_every=2)
    assert load_problem(p.to_dict()) == p and diffsim_env.Problem.from_yaml(p.to_yaml()) == p
    k = p.knobs
    assert k["key"] == "mpc_weights"
    weights = ["position", "along", "heading", "effort", "rate"]
    assert k["names"] == [*weights, "kp_r", "kp_l", "ki_r", "ki_l"]
    assert k["values"][5:] == p.gains[3:]
    v = [*k["values"][:5], 0.1, 0.2, 0.0, 0.05]
    q = p.with_knobs(v)
    assert q.knobs["values"] == v and q.gains[:3] == p.gains[:3] and q.gains[3:] == v[5:]
    with pytest.raises(ValueError, match=r"^knobs\.kp_l: must be >= 0"):
        p.with_knobs([*v[:6], -1, *v[7:]])
    # Knob rows of the variant run as one batch, each equal to its own problem.
    seeds = np.arange(9_170_000_000, 9_170_000_003)
    out = batch_rollout(p, [k["values"], v], seeds)
    for m, row in enumerate([k["values"], v]):
        own = Simulator(p.with_knobs(row), seed=int(seeds[1])).run()
        assert out["tracking_cost"][m, 1] == own["tracking_cost"]
    # A plain MPC problem keeps its four weights (what mpc_weight_names() lists).
    assert MPC.knobs["names"] == diffsim_env._core.mpc_weight_names()


def test_a_variant_pickles_mid_episode_bit_for_bit():
    sim = Simulator(CASCADE, seed=5)
    for _ in range(123):  # mid-plan: 123 is odd, the solve was at 122
        sim.tick()
    clone = pickle.loads(pickle.dumps(sim))
    for _ in range(200):
        assert sim.tick() == clone.tick()
    assert_residual_env_pickles(CASCADE, steps=41)


def test_a_variants_vector_env_equals_its_single_envs():
    n, steps = 3, 60
    envs = gym.make_vec(
        "diffsim_env:DiffDriveWheels-v0", num_envs=n, problem=CASCADE, residual=True
    )
    rng = np.random.default_rng(2)
    actions = rng.uniform(-1, 1, size=(steps, n, 2)).astype(np.float32)
    envs.reset(seed=20)
    out = [envs.step(actions[t]) for t in range(steps)]
    for i in range(n):
        env = gym.make("diffsim_env:DiffDriveWheels-v0", problem=CASCADE, residual=True)
        env.reset(seed=20 + i)
        for t in range(steps):
            obs, r, *_ = env.step(actions[t, i])
            assert np.array_equal(out[t][0][i], obs) and out[t][1][i] == r, (i, t)
    envs.close()
    # Its own controller in batch_rollout equals the simulator, no fallback.
    seeds = np.arange(9_180_000_000, 9_180_000_004)
    res = batch_rollout(CASCADE, None, seeds)
    for j, s in enumerate(seeds):
        assert res["tracking_cost"][0, j] == Simulator(CASCADE, seed=int(s)).run()["tracking_cost"]
    assert res["mpc_fallbacks"].sum() == 0


def test_tune_reaches_a_cascades_weights_and_loop_gains(tmp_path):
    pytest.importorskip("optuna")
    from diffsim_env.tune import tune

    p = mpc_problem(inner="pi", along=2.0)
    s = tune(p, trials=5, realizations=4, heldout_seeds=8, output=tmp_path, progress=False)
    names = ["position", "along", "heading", "effort", "rate", "kp_r", "kp_l", "ki_r", "ki_l"]
    assert s["tuned"] == names and len(s["tuned_mpc_weights"]) == 9
    tuned = load_problem(tmp_path / "tuned.yaml")
    assert tuned.knobs["values"] == pytest.approx(s["tuned_mpc_weights"])
    assert tuned.gains[3:] == pytest.approx(s["tuned_mpc_weights"][5:])
    assert tuned.to_dict()["controller"]["mpc"]["inner"] == "pi"

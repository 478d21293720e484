"""The training scripts (a short real run of each) and `diffsim evaluate`."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from conftest import DEFAULT_RUNS

import diffsim_env
from diffsim_env import batch_rollout

pytest.importorskip("stable_baselines3")
ROOT = Path(__file__).resolve().parents[1]
CONFIGS = sorted((ROOT / "train" / "configs").glob("*.yaml"))


def run(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, *args], cwd=cwd, capture_output=True, text=True, timeout=900
    )


def evaluate_cli(model: Path, *args: str) -> subprocess.CompletedProcess:
    """``diffsim evaluate --model MODEL ARGS``."""
    return run("-m", "diffsim_env", "evaluate", "--model", str(model), *args)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> dict[str, Path]:
    """Every default config trained for a few thousand steps."""
    out = {}
    for cfg in CONFIGS:
        d = tmp_path_factory.mktemp(cfg.stem)
        r = run(
            "-m",
            "train.train",
            str(cfg),
            "--timesteps",
            "3000",
            "--num-envs",
            "4",
            "--out",
            str(d),
            "--no-progress",
        )
        assert r.returncode == 0, r.stderr
        out[cfg.stem] = d
    return out


def test_the_six_default_runs_exist():
    # ppo_residual_mpc: the short MPC training run of the suite (the fixture trains each).
    assert {c.stem for c in CONFIGS} == set(DEFAULT_RUNS)


@pytest.mark.slow
def test_each_script_saves_a_model_that_evaluate_loads(trained, tmp_path):
    for name, d in trained.items():
        for f in ("model.zip", "config.yaml"):
            assert (d / f).is_file(), (name, f)
        assert (d / "vecnormalize.pkl").is_file()
        assert list((d / "tb").iterdir()), "TensorBoard logs"
        # The learning curve: a point at the start and one at the end, on validation tasks,
        # with the static controllers on the same tasks.
        curve = np.loadtxt(d / "curve.csv", delimiter=",", skiprows=1, ndmin=2)
        assert curve.shape[0] >= 2 and curve[0, 0] < curve[-1, 0] and (curve[:, 2] > 0).all()
        assert (d / "curve.png").stat().st_size > 1000
        import yaml

        trained_cfg = yaml.safe_load((d / "config.yaml").read_text())["trained"]
        assert set(trained_cfg["validation_baselines"]) == {
            "random_tracks gains",
            "random_tracks_tuned gains",
            "random_tracks_mpc mpc",
        }
        assert trained_cfg["validation_cost"] == pytest.approx(curve[:, 2].min())
        r = evaluate_cli(
            d / "model.zip",
            "--episodes",
            "3",
            "--seed",
            "500",
            "--out-dir",
            str(tmp_path),
            "--name",
            name,
            "--quiet",
            *([] if name == "ppo_gains" else ["--no-replay"]),
        )
        assert r.returncode == 0, (name, r.stderr)
        res = json.loads((tmp_path / "results" / f"eval_{name}.json").read_text())
        assert res["episodes"] == 3 and res["algo"] in ("PPO", "SAC")
        rows = np.loadtxt(tmp_path / "results" / f"eval_{name}.csv", delimiter=",", skiprows=1)
        assert rows.shape[0] == 3
        assert "tracking_cost" in r.stdout and "worst 1% share" in r.stdout
    assert (tmp_path / "visualize" / "eval_ppo_gains_replay.html").is_file()
    assert (tmp_path / "visualize" / "eval_ppo_gains_replay.pdf").is_file()


def test_seeds_at_the_top_of_the_range_are_written_exactly(tmp_path):
    # The fast twin of the test below, on a bundled model: seeds near 2**64, which a float
    # (or '%g') would round to 1.8446744073709552e+19 for every one of them.
    pytest.importorskip("stable_baselines3")
    from diffsim_env.evaluate import evaluate

    seed = 2**64 - 3
    res = evaluate("ppo_gains", episodes=3, seed=seed, out_dir=tmp_path, replay_episode=False)
    lines = (tmp_path / "results" / "eval_ppo_gains.csv").read_text().splitlines()
    assert [line.split(",")[0] for line in lines[1:]] == [str(seed + i) for i in range(3)]
    saved = json.loads((tmp_path / "results" / "eval_ppo_gains.json").read_text())
    assert saved["seeds"] == [seed, seed + 2] == res["seeds"]
    assert set(saved["worst_tasks"]["seeds"]) <= {seed, seed + 1, seed + 2}


@pytest.mark.slow
def test_seeds_in_csv_and_json_are_exact_integers(trained, tmp_path):
    from diffsim_env.evaluate import evaluate

    seed = 11_000_000_074  # '%g' would write 1.1e+10 for every one of these
    res = evaluate(
        trained["ppo_gains"] / "model.zip",
        episodes=3,
        seed=seed,
        out_dir=tmp_path,
        replay_episode=False,
    )
    lines = (tmp_path / "results" / "eval_ppo_gains.csv").read_text().splitlines()
    assert [int(line.split(",")[0]) for line in lines[1:]] == [seed, seed + 1, seed + 2]
    saved = json.loads((tmp_path / "results" / "eval_ppo_gains.json").read_text())
    assert saved["seeds"] == [seed, seed + 2] and res["seeds"] == [seed, seed + 2]
    assert set(saved["worst_tasks"]["seeds"]) <= {seed, seed + 1, seed + 2}
    # A task's row reproduces: the default controller on that exact seed.
    p = diffsim_env.load_problem("random_tracks_tuned")
    header = lines[0].split(",")
    row = [float(x) for x in lines[2].split(",")]
    cost = batch_rollout(p, p.gains, [int(lines[2].split(",")[0])])["tracking_cost"][0, 0]
    assert row[header.index("default_tracking_cost")] == pytest.approx(cost, rel=1e-9)


@pytest.mark.slow
def test_default_row_equals_batch_rollout_and_zero_actions(trained, tmp_path):
    from diffsim_env.evaluate import evaluate

    res = evaluate(
        trained["ppo_gains"] / "model.zip",
        episodes=5,
        seed=77,
        out_dir=tmp_path,
        replay_episode=False,
    )
    rows = np.loadtxt(tmp_path / "results" / "eval_ppo_gains.csv", delimiter=",", skiprows=1)
    header = (tmp_path / "results" / "eval_ppo_gains.csv").read_text().splitlines()[0].split(",")
    default_cost = rows[:, header.index("default_tracking_cost")]
    # ppo_gains acts on the tuned controller: its default row is the tuned gains, and its
    # default baseline the untuned gains of random_tracks, on the same tasks.
    problem = diffsim_env.load_problem("random_tracks_tuned")
    untuned = diffsim_env.load_problem("random_tracks").gains
    both = batch_rollout(problem, [problem.gains, untuned], np.arange(77, 82))["tracking_cost"]
    expect = both[0]
    assert np.allclose(default_cost, expect, rtol=1e-9)
    base = res["baselines"]["random_tracks"]
    assert base["controller"]["gains"] == untuned
    # MPC is a default baseline too, on the same tasks with its own controller.
    mpc = res["baselines"]["random_tracks_mpc"]
    assert mpc["controller"]["type"] == "mpc"
    assert np.allclose(
        rows[:, header.index("random_tracks_mpc_tracking_cost")],
        batch_rollout("random_tracks_mpc", None, np.arange(77, 82))["tracking_cost"][0],
        rtol=1e-9,
    )
    assert np.allclose(rows[:, header.index("random_tracks_tracking_cost")], both[1], rtol=1e-9)
    assert base["tracking_cost"]["mean"] == pytest.approx(float(np.mean(both[1])))
    policy = rows[:, header.index("policy_tracking_cost")]
    d = base["difference"]
    assert d["tracking_cost_policy_minus_default"]["mean"] == pytest.approx(
        float(np.mean(policy - both[1]))
    )
    assert d["policy_better_fraction"] == pytest.approx(float(np.mean(policy < both[1])))
    # The same tasks through the gain env with action 0 (the default controller).
    env = gym.make("diffsim_env:DiffDriveGains-v0", problem="random_tracks_tuned")
    for i, s in enumerate(range(77, 82)):
        env.reset(seed=s)
        while True:
            *_, term, trunc, info = env.step(np.zeros(7, np.float32))
            if term or trunc:
                break
        assert info["tracking_cost"] == expect[i]
    assert res["default"]["tracking_cost"]["mean"] == pytest.approx(float(np.mean(expect)))


@pytest.mark.slow
@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--env", "CartPole-v1"], "unknown environment id"),
        (["--env", "DiffDriveWheels-v0"], "trained on DiffDriveGains-v0, not DiffDriveWheels-v0"),
        (["--episodes", "0"], "--episodes must be in [1, 1048576], got 0"),
        (["--episodes", "1000000000"], "--episodes must be in [1, 1048576], got 1000000000"),
        (["--episodes", "1000000"], "--episodes: 1000000 environments x "),  # ticks per step
        (
            ["--episodes", "2", "--seed", str(2**64 - 1)],
            "--seed must be in [0, 2**64 - --episodes (2)], got 18446744073709551615",
        ),
        (["--problem", "nope"], "no bundled problem 'nope'"),
        (["--baseline", "nope"], "--baseline: no bundled problem 'nope'"),
        (["--baseline", "default"], "--baseline: 'default' is a reserved name"),
    ],
)
def test_evaluate_bad_arguments(trained, tmp_path, extra, message):
    r = evaluate_cli(trained["ppo_gains"] / "model.zip", "--out-dir", str(tmp_path), *extra)
    assert r.returncode == 2
    lines = [x for x in r.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and message in lines[0], r.stderr


@pytest.mark.slow
def test_model_for_the_wrong_env_is_refused(trained, tmp_path):
    # A gains model whose config claims the wheel env: the spaces do not match.
    d = tmp_path / "wrong"
    d.mkdir()
    (d / "model.zip").write_bytes((trained["ppo_gains"] / "model.zip").read_bytes())
    cfg = (trained["ppo_gains"] / "config.yaml").read_text()
    (d / "config.yaml").write_text(
        cfg.replace("env_id: DiffDriveGains-v0", "env_id: DiffDriveWheels-v0")
    )
    r = evaluate_cli(d / "model.zip", "--episodes", "2", "--out-dir", str(tmp_path))
    assert r.returncode == 2 and "a model for another env" in r.stderr, r.stderr
    r = evaluate_cli(tmp_path / "missing.zip")
    assert r.returncode == 2 and "no such model file" in r.stderr


def test_randomize_min_greater_than_max_is_one_clear_error(tmp_path):
    text = (ROOT / "diffsim_env" / "problems" / "random_tracks.yaml").read_text()
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("slip: [0.0, 0.15]", "slip: [0.2, 0.15]"))
    r = run("-m", "diffsim_env", "simulate", "--problem", str(bad), "--out-dir", str(tmp_path))
    assert r.returncode == 2
    assert (
        r.stderr.strip()
        == "diffsim simulate: error: randomize.robot.slip: min must be <= max, got [0.2, 0.15]"
    )


def test_train_script_bad_config(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("algo: DQN\nenv_id: DiffDriveGains-v0\ntotal_timesteps: 10\n")
    r = run("-m", "train.train", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "algo must be one of" in r.stderr


def test_paired_difference_counts_a_crash_as_a_loss():
    from diffsim_env.evaluate import paired

    policy = np.array([1.0, 2.0, 0.5, 0.1])
    other = np.array([2.0, 1.0, 1.0, 1.0])
    d = paired(policy, other)
    assert d["policy_better_fraction"] == 0.75
    assert d["tracking_cost_policy_minus_default"]["mean"] == pytest.approx(-0.35)
    # The last task's low cost is the mean of a short episode that ended in a crash.
    lost = np.array([False, False, False, True])
    assert paired(policy, other, lost)["policy_better_fraction"] == 0.5
    # One task has no interval: never significant.
    assert not paired(policy[:1], other[:1])["significant"]
    # Per-task relative differences -0.5, +1, -0.5, -0.9: their median is -0.5.
    assert d["median_relative_change"] == pytest.approx(-0.5)


def test_the_tail_share_and_the_worst_tasks():
    from diffsim_env.evaluate import summarize, tail_share, worst_tasks

    cost = np.ones(1000)
    cost[[17, 400]] = [500.0, 300.0]
    # The worst 1% (10 tasks) hold 808 of 1798.
    assert tail_share(cost) == pytest.approx(808 / 1798)
    assert list(worst_tasks(cost)[:2]) == [17, 400] and len(worst_tasks(cost)) == 10
    assert tail_share(np.ones(50)) == pytest.approx(1 / 50)  # at least one task
    s = summarize(
        {m: cost for m in ("tracking_cost", "rms_pos", "rms_heading", "final_error")}
        | {"collided": np.zeros(1000, bool)}
    )
    assert s["median_tracking_cost"] == 1.0 and s["worst_1pct_share"] == pytest.approx(808 / 1798)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ("eval_episodes: 0\n", "eval_episodes must be an integer >= 1"),
        ("max_minutes: -1\n", "max_minutes must be a number > 0"),
        ("hyperparams: {learning_rate: lin_x}\n", "hyperparams.learning_rate: expected a number"),
        ("actor_warmup_steps: -1\n", "actor_warmup_steps must be an integer >= 0"),
        ("actor_warmup_steps: 100\n", "actor_warmup_steps is for SAC only"),
        ("actor_lr_scale: 0\n", "actor_lr_scale must be a number > 0"),
        ("actor_lr_scale: 0.5\n", "actor_lr_scale is for SAC only"),
        ("critic_layer_norm: 1\n", "critic_layer_norm must be true or false"),
        ("critic_layer_norm: true\n", "critic_layer_norm is for SAC only"),
    ],
)
def test_train_config_values_are_checked(tmp_path, extra, message):
    from train.train import build_model, load_config

    cfg = tmp_path / "c.yaml"
    cfg.write_text("algo: PPO\nenv_id: DiffDriveGains-v0\ntotal_timesteps: 10\n" + extra)
    with pytest.raises(ValueError, match=message):
        build_model(load_config(cfg), None, None)


@pytest.mark.parametrize(("warmup", "scale"), [(0, 1.0), (10_000, 1.0), (0, 0.1)])
def test_sac_zero_init_and_actor_learning_rate(tmp_path, warmup, scale):
    """zero_init_action starts the residual policy at action 0; with actor_warmup_steps the
    actor stays exactly there while the critics learn, and without it the actor moves, at
    actor_lr_scale times the critics' learning rate."""
    import torch

    from train.train import build_model, load_config, make_venv

    cfg = tmp_path / "c.yaml"
    cfg.write_text(
        "algo: SAC\nenv_id: DiffDriveWheels-v0\ntotal_timesteps: 400\nnum_envs: 2\n"
        "env_kwargs: {problem: random_tracks_tuned, residual: true, decision_ticks: 5}\n"
        "hyperparams: {learning_starts: 100, batch_size: 32}\n"
        f"zero_init_action: true\nactor_warmup_steps: {warmup}\nactor_lr_scale: {scale}\n"
    )
    c = load_config(cfg)
    model = build_model(c, make_venv(c), None)
    actor0 = [t.detach().clone() for t in model.actor.parameters()]
    critic0 = [t.detach().clone() for t in model.critic.parameters()]
    obs = model.env.reset()
    assert np.all(model.predict(obs, deterministic=True)[0] == 0.0)
    model.learn(400)

    def unchanged(before, module):
        return all(torch.equal(a, b) for a, b in zip(before, module.parameters(), strict=True))

    actor_same, critic_same = unchanged(actor0, model.actor), unchanged(critic0, model.critic)
    assert not critic_same
    assert actor_same == (warmup > 0)
    lr = (model.actor.optimizer.param_groups[0]["lr"], model.critic.optimizer.param_groups[0]["lr"])
    assert lr == pytest.approx(((0.0 if warmup else scale) * lr[1], 3e-4))


def test_sac_layer_norm_critics_train_save_and_load(tmp_path):
    """critic_layer_norm puts a LayerNorm after each hidden layer of both critics and their
    targets (not the actor); the norms learn, and the saved model loads with them."""
    import torch
    from stable_baselines3 import SAC

    from diffsim_env.sb3 import LayerNormSACPolicy
    from train.train import build_model, load_config, make_venv

    cfg = tmp_path / "c.yaml"
    cfg.write_text(
        "algo: SAC\nenv_id: DiffDriveWheels-v0\ntotal_timesteps: 300\nnum_envs: 2\n"
        "env_kwargs: {problem: random_tracks, decision_ticks: 5}\n"
        "hyperparams: {learning_starts: 100, batch_size: 32, policy_kwargs: {net_arch: [16, 8]}}\n"
        "critic_layer_norm: true\n"
    )
    c = load_config(cfg)
    model = build_model(c, make_venv(c), None)
    assert isinstance(model.policy, LayerNormSACPolicy)

    def norms(module):
        return [m for m in module.modules() if isinstance(m, torch.nn.LayerNorm)]

    for critic in (model.critic, model.critic_target):
        assert [n.normalized_shape for n in norms(critic)] == [(16,), (8,)] * 2
        for q in critic.q_networks:
            kinds = [type(m).__name__ for m in q]
            assert kinds == ["Linear", "LayerNorm", "ReLU"] * 2 + ["Linear"]
    assert not norms(model.actor)
    weight0 = norms(model.critic)[0].weight.detach().clone()
    obs = model.env.reset()
    model.learn(300)
    assert not torch.equal(weight0, norms(model.critic)[0].weight)
    model.save(tmp_path / "m.zip")
    loaded = SAC.load(tmp_path / "m.zip", device="cpu")
    assert isinstance(loaded.policy, LayerNormSACPolicy)
    for a, b in zip(model.critic.parameters(), loaded.critic.parameters(), strict=True):
        assert torch.equal(a, b)
    np.testing.assert_array_equal(
        model.predict(obs, deterministic=True)[0], loaded.predict(obs, deterministic=True)[0]
    )


def test_a_trained_output_runs_on_board_as_in_its_environment(trained):
    from diffsim_env import Onboard
    from diffsim_env.evaluate import load_policy, load_run, replay

    for name, d in trained.items():
        path, cfg = load_run(d)
        log, task, _ = replay(load_policy(path, cfg), seed=5)
        board = Onboard(task, policy=d)
        for k in range(len(log["k"])):
            enc = (log["ur_hat"][k], log["ul_hat"][k])
            meas = (log["meas_x"][k], log["meas_y"][k], log["meas_theta"][k])
            assert board.step(enc, meas) == (log["ur_cmd"][k], log["ul_cmd"][k]), (name, k)

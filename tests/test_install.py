"""The install without traps: training from anywhere, a missing optional dependency named by
its extra, and stable-baselines3's evaluation on the native VecEnv without a Monitor warning."""

from __future__ import annotations

import subprocess
import sys
import warnings

import pytest


def run(*args: str, cwd, code: str | None = None) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-c", code] if code else [sys.executable, *args]
    return subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=300)


HIDE = "import sys\nfor m in {mods!r}: sys.modules[m] = None\n"


@pytest.mark.parametrize(
    ("mods", "command"),
    [
        (["scipy", "optuna"], ["tune", "--trials", "2", "--output", "out"]),
        (["stable_baselines3", "torch"], ["evaluate", "--model", "ppo_gains", "--episodes", "2"]),
        (["yaml"], ["train", "ppo_gains", "--timesteps", "8"]),
        # SB3 raised a plain ImportError for it, once training had started: an internal error.
        (["tensorboard"], ["train", "ppo_gains", "--timesteps", "8"]),
    ],
)
def test_a_missing_optional_dependency_names_its_extra(tmp_path, mods, command):
    code = HIDE.format(mods=mods) + (
        f"from diffsim_env.cli import main\nraise SystemExit(main({command!r}))\n"
    )
    r = run(cwd=tmp_path, code=code)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith(f"diffsim {command[0]}: error: ")
    assert 'is not installed (an optional dependency): pip install "diffsim-env[train]"' in lines[0]
    assert not list(tmp_path.iterdir()), "a failed command leaves nothing behind"


def test_another_missing_module_is_still_an_internal_error(tmp_path):
    code = (
        "import diffsim_env.cli as cli\n"
        "def boom(args):\n    import not_a_diffsim_dependency  # noqa\n"
        "p = cli.build_parser\n"
        "def build():\n"
        "    parser = p()\n"
        "    sub = next(a for a in parser._actions if a.dest == 'command')\n"
        "    sub.choices['plan'].set_defaults(func=boom)\n"
        "    return parser\n"
        "cli.build_parser = build\n"
        "raise SystemExit(cli.main(['plan']))\n"
    )
    r = run(cwd=tmp_path, code=code)
    assert r.returncode == 1 and "internal error: ModuleNotFoundError" in r.stderr, r.stderr


def test_train_from_anywhere(tmp_path):
    r = run("-m", "diffsim_env.train", "--help", cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.startswith("usage: diffsim train"), r.stderr
    r = run("-m", "diffsim_env", "train", "--help", cwd=tmp_path)
    assert r.returncode == 0 and "bundled model" in r.stdout, r.stderr
    r = run("-m", "diffsim_env", "train", "no_such_config.yaml", cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.startswith("diffsim train: error: "), r.stderr
    r = run("-m", "diffsim_env", "--help", cwd=tmp_path)
    assert "train" in r.stdout


def test_a_bundled_models_config_is_a_run_config():
    from diffsim_env.train import load_config

    cfg = load_config("ppo_gains")
    assert cfg["algo"] == "PPO" and cfg["env_id"] == "DiffDriveGains-v0"
    assert "trained" not in cfg


def test_evaluate_policy_on_the_native_vecenv_does_not_ask_for_a_monitor():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor

    from diffsim_env.sb3 import DiffDriveVecEnv

    venv = DiffDriveVecEnv("DiffDriveGains-v0", num_envs=2, problem="ideal", seed=0)
    assert venv.env_is_wrapped(Monitor) == [True, True]
    assert venv.env_is_wrapped(type(None)) == [False, False]
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=16, seed=0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rewards, lengths = evaluate_policy(
            model, venv, n_eval_episodes=2, return_episode_rewards=True
        )
    assert not [w for w in caught if "Monitor" in str(w.message)]
    assert len(rewards) == 2 and all(n == lengths[0] for n in lengths)
    venv.close()


def test_a_source_folder_without_the_extension_says_what_to_do(tmp_path):
    """The clone trap: Python started inside a clone finds its diffsim_env/ folder (no compiled
    extension) before the installed package."""
    import shutil

    import diffsim_env

    src = tmp_path / "diffsim_env"
    src.mkdir()
    shutil.copy(diffsim_env.__file__, src / "__init__.py")
    r = run(cwd=tmp_path, code="import diffsim_env")
    assert r.returncode == 1
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("ModuleNotFoundError: No module named 'diffsim_env._core': ")
    assert "pip install -e ." in last and "another directory" in last


def test_the_declared_rust_version_builds_every_locked_dependency():
    # Cargo.toml said 1.80 while the locked nalgebra needs 1.89: the minimum must be the
    # highest that any locked dependency declares.
    import json
    import shutil
    import tomllib
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    if shutil.which("cargo") is None:
        pytest.skip("no cargo")
    meta = subprocess.run(
        ["cargo", "metadata", "--format-version", "1", "--locked", "--offline"],
        cwd=root, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    if meta.returncode != 0:  # the registry's index is not here yet (the build fetches it)
        pytest.skip(f"cargo metadata --offline: {meta.stderr.strip().splitlines()[-1:]}")
    m = json.loads(meta.stdout)
    used = {n["id"] for n in m["resolve"]["nodes"]}

    def version(v: str) -> tuple[int, ...]:
        return tuple(int(x) for x in v.split("."))[:2]

    need = max(
        (version(p["rust_version"]), p["name"])
        for p in m["packages"]
        if p["id"] in used and p.get("rust_version") and p["name"] != "diffsim"
    )
    declared = tomllib.loads((root / "Cargo.toml").read_text())["package"]["rust-version"]
    assert version(declared) >= need[0], f"{need[1]} needs Rust {need[0]}, declared {declared}"
    readme = (root / "README.md").read_text()
    assert f"needs Rust {declared} or" in readme.replace("\n", " ")

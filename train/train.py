"""Train a stable-baselines3 agent on a diffsim environment from a run config.

    python -m train.train train/configs/ppo_gains.yaml [--timesteps N] [--out DIR] [--seed S]

A run config (YAML) names the algorithm (PPO or SAC), the environment id and its keyword
arguments, the number of native vector sub-environments, VecNormalize settings, the
algorithm's hyperparameters and the total timesteps. The run directory (default
``runs/<config name>``) gets:

- ``model.zip``: the final model; ``vecnormalize.pkl``: the observation/reward statistics;
- ``config.yaml``: the config as run (with overrides), the command, wall time and versions;
- ``checkpoints/``: periodic checkpoints; ``tb/``: TensorBoard logs.

``diffsim evaluate --model RUN_DIR/model.zip`` reads ``config.yaml`` and ``vecnormalize.pkl``
beside the model.
"""

from __future__ import annotations

import argparse
import platform
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import yaml

ALGOS = ("PPO", "SAC")


def load_config(path: str | Path) -> dict[str, Any]:
    """A run config, checked for the keys every run needs."""
    cfg = yaml.safe_load(Path(path).read_text())
    if not isinstance(cfg, dict):
        raise ValueError(f"{path}: a run config must be a mapping")
    for key in ("algo", "env_id", "total_timesteps"):
        if key not in cfg:
            raise ValueError(f"{path}: missing key {key!r}")
    if cfg["algo"] not in ALGOS:
        raise ValueError(f"{path}: algo must be one of {ALGOS}, got {cfg['algo']!r}")
    cfg.setdefault("env_kwargs", {})
    cfg.setdefault("num_envs", 16)
    cfg.setdefault("seed", 0)
    cfg.setdefault("vecnormalize", {"norm_obs": True, "norm_reward": True})
    cfg.setdefault("hyperparams", {})
    cfg.setdefault("checkpoint_every", max(1, int(cfg["total_timesteps"]) // 5))
    cfg.setdefault("torch_threads", 1)
    return cfg


def make_venv(cfg: dict[str, Any], num_envs: int | None = None, seed: int | None = None):
    """The native SB3 VecEnv of a run config (before VecNormalize)."""
    from diffsim_env.sb3 import DiffDriveVecEnv

    return DiffDriveVecEnv(
        cfg["env_id"],
        num_envs=int(num_envs or cfg["num_envs"]),
        seed=cfg["seed"] if seed is None else seed,
        **cfg["env_kwargs"],
    )


def build_model(cfg: dict[str, Any], venv: Any, tb_dir: str | None) -> Any:
    """The algorithm of ``cfg`` on ``venv``."""
    import stable_baselines3 as sb3

    hp = dict(cfg["hyperparams"])
    policy_kwargs = hp.pop("policy_kwargs", None)
    algo = getattr(sb3, cfg["algo"])
    return algo(
        "MlpPolicy",
        venv,
        seed=int(cfg["seed"]),
        tensorboard_log=tb_dir,
        policy_kwargs=policy_kwargs,
        verbose=0,
        device="cpu",
        **hp,
    )


def train(
    cfg: dict[str, Any], out: Path, progress_bar: bool = True, quiet: bool = False
) -> dict[str, Any]:
    """Train one run; returns the run summary written into ``out/config.yaml``."""
    import stable_baselines3 as sb3
    import torch
    from stable_baselines3.common.callbacks import CheckpointCallback
    from stable_baselines3.common.vec_env import VecNormalize

    import diffsim_env

    torch.set_num_threads(int(cfg["torch_threads"]))
    out.mkdir(parents=True, exist_ok=True)
    # The config goes beside the run first, so that an interrupted run still has it.
    (out / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    venv = make_venv(cfg)
    vn = cfg["vecnormalize"]
    if vn:
        venv = VecNormalize(venv, gamma=cfg["hyperparams"].get("gamma", 0.99), **vn)
    model = build_model(cfg, venv, str(out / "tb"))
    every = max(1, int(cfg["checkpoint_every"]) // venv.num_envs)
    callbacks = [
        CheckpointCallback(
            save_freq=every,
            save_path=str(out / "checkpoints"),
            name_prefix="model",
            save_vecnormalize=bool(vn),
        )
    ]
    t0 = time.perf_counter()
    model.learn(
        total_timesteps=int(cfg["total_timesteps"]),
        callback=callbacks,
        # On a terminal only: in a file or a CI log every update of the bar is a line.
        progress_bar=progress_bar and not quiet and sys.stderr.isatty(),
        tb_log_name="run",
    )
    wall = time.perf_counter() - t0
    model.save(out / "model.zip")
    if vn:
        venv.save(str(out / "vecnormalize.pkl"))
    summary = {
        **cfg,
        "trained": {
            "timesteps": int(model.num_timesteps),
            "wall_seconds": round(wall, 1),
            "command": "python -m train.train " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
            "machine": platform.processor() or platform.machine(),
            "versions": {
                "diffsim": diffsim_env.__version__,
                "stable_baselines3": sb3.__version__,
                "torch": str(torch.__version__),
                "python": platform.python_version(),
            },
        },
    }
    (out / "config.yaml").write_text(yaml.safe_dump(summary, sort_keys=False))
    if not quiet:
        print(
            f"trained {cfg['algo']} on {cfg['env_id']} for {model.num_timesteps} steps in {wall:.0f} s -> {out}"
        )
    venv.close()
    return summary


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("config", help="run config (YAML), e.g. train/configs/ppo_gains.yaml")
    p.add_argument("--timesteps", type=int, help="override total_timesteps")
    p.add_argument("--num-envs", type=int, help="override num_envs")
    p.add_argument("--seed", type=int, help="override seed")
    p.add_argument("--out", help="run directory (default: runs/<config name>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    try:
        cfg = load_config(args.config)
        if args.timesteps is not None:
            if args.timesteps < 1:
                raise ValueError(f"--timesteps must be >= 1, got {args.timesteps}")
            cfg["total_timesteps"] = args.timesteps
        if args.num_envs is not None:
            cfg["num_envs"] = args.num_envs
        if args.seed is not None:
            cfg["seed"] = args.seed
        cfg["name"] = cfg.get("name", Path(args.config).stem)
        out = Path(args.out or Path("runs") / cfg["name"])
        train(cfg, out, progress_bar=not args.no_progress)
    except (ValueError, OSError) as e:
        print(f"train: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

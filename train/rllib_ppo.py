"""PPO from Ray RLlib (new API stack) on a diffsim environment: the scale-out path.

    python -m train.rllib_ppo --env DiffDriveGains-v0 --env-runners 2 --iterations 100 \\
        --out runs/rllib_ppo_gains
    python -m train.rllib_ppo ... --address auto   # join a running Ray cluster

Each of the N env runners (Ray actors, on any machine of the cluster) steps one native
diffsim vector env of ``--envs-per-runner`` sub-environments (``gymnasium.make_vec`` with
the ``vector_entry_point`` mode: the sub-environments step inside Rust, no per-env Python
objects), and the learner runs on the driver. The hyperparameters are those of the shipped
SB3 models, read from their run configs (``train/configs/ppo_gains.yaml``,
``ppo_residual.yaml``): the same environment settings, initial learning rate, clipping, GAE,
minibatch and network, and observation normalization (RLlib's ``MeanStdFilter`` in place of
SB3's VecNormalize).

RLlib pins its own gymnasium (1.2 for Ray 2.61), so it lives in a virtual environment of its
own: ``bash scripts/setup_rllib.sh`` makes ``.venv-rllib``. Writes ``OUT/checkpoint/`` and
``OUT/summary.json`` (per-iteration steps, returns and throughput).
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

#: The SB3 run config each id's settings come from.
CONFIGS = {"DiffDriveGains-v0": "ppo_gains.yaml", "DiffDriveWheels-v0": "ppo_residual.yaml"}


def preset(name: str) -> dict[str, Any]:
    """The environment settings and PPO hyperparameters of the shipped SB3 model for id
    ``name``, read from its run config (``train/configs/``), so that the two cannot drift."""
    import yaml

    cfg = yaml.safe_load((Path(__file__).parent / "configs" / CONFIGS[name]).read_text())
    hp = cfg["hyperparams"]
    lr = hp.get("learning_rate", 3e-4)
    return {
        "env_config": dict(cfg["env_kwargs"]),
        # SB3's "lin_X" decays to 0 over the run; RLlib starts at the same X.
        "lr": float(str(lr).removeprefix("lin_")),
        "gamma": float(hp.get("gamma", 0.99)),
        "lambda_": float(hp.get("gae_lambda", 0.95)),
        "clip_param": float(hp.get("clip_range", 0.2)),
        "minibatch_size": int(hp.get("batch_size", 64)),
        "fcnet_hiddens": list(hp.get("policy_kwargs", {}).get("net_arch", [64, 64])),
    }


def build_config(
    env_id: str,
    env_runners: int,
    envs_per_runner: int,
    rollout_steps: int = 256,
    seed: int = 0,
    num_epochs: int = 10,
    env_config: dict[str, Any] | None = None,
) -> Any:
    """The RLlib ``PPOConfig`` (new API stack) for ``env_id``; ``env_config`` entries
    override the preset's environment arguments."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.connectors.env_to_module import MeanStdFilter
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    name = env_id.split(":")[-1]
    if name not in CONFIGS:
        raise ValueError(f"--env: expected one of {sorted(CONFIGS)}, got {env_id!r}")
    pre = preset(name)
    # With no remote runner the driver samples; otherwise each runner samples its share.
    runners = max(1, env_runners)
    batch = runners * envs_per_runner * rollout_steps
    return (
        PPOConfig()
        .environment(f"diffsim_env:{name}", env_config={**pre["env_config"], **(env_config or {})})
        .env_runners(
            num_env_runners=env_runners,
            num_envs_per_env_runner=envs_per_runner,
            # The env creator returns diffsim's own gymnasium VectorEnv (stepped in Rust).
            gym_env_vectorize_mode="vector_entry_point",
            rollout_fragment_length=rollout_steps,
            env_to_module_connector=lambda env, spaces=None, device=None: MeanStdFilter(),
            num_cpus_per_env_runner=1,
        )
        .learners(num_learners=0)
        .training(
            lr=pre["lr"],
            gamma=pre["gamma"],
            lambda_=pre["lambda_"],
            clip_param=pre["clip_param"],
            entropy_coeff=0.0,
            num_epochs=num_epochs,
            train_batch_size_per_learner=batch,
            minibatch_size=min(pre["minibatch_size"], batch),
        )
        .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=pre["fcnet_hiddens"]))
        .debugging(seed=seed)
    )


def _get(d: dict[str, Any], *keys: str, default: Any = None) -> Any:
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return default
        d = d[k]
    return d


def _float(v: Any) -> float | None:
    return None if v is None else float(v)


def iteration_summary(result: dict[str, Any], wall: float) -> dict[str, Any]:
    """Steps, returns and throughput of one ``algo.train()`` result."""
    steps = _get(result, "env_runners", "num_env_steps_sampled", default=0)
    # The driver's wall time for gathering the batch from all env runners (in parallel).
    sampling = _get(result, "timers", "env_runner_sampling_timer", default=None)
    out = {
        "env_steps": int(steps),
        "env_steps_lifetime": int(
            _get(result, "env_runners", "num_env_steps_sampled_lifetime", default=0)
        ),
        "episode_return_mean": _float(_get(result, "env_runners", "episode_return_mean")),
        "episodes": int(_get(result, "env_runners", "num_episodes", default=0)),
        "wall_seconds": wall,
        "steps_per_second": steps / wall if wall > 0 else None,
    }
    if isinstance(sampling, int | float) and sampling > 0:
        out["sampling_seconds"] = float(sampling)
        out["sampling_steps_per_second"] = steps / float(sampling)
    return out


def train(
    env_id: str,
    env_runners: int,
    envs_per_runner: int,
    iterations: int,
    out: Path | None = None,
    address: str | None = None,
    seed: int = 0,
    rollout_steps: int = 256,
    num_epochs: int = 10,
    quiet: bool = False,
    env_config: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Train for ``iterations`` PPO iterations; returns (and writes) the summary."""
    import ray
    import torch

    torch.set_num_threads(1)
    if not ray.is_initialized():
        if address:
            ray.init(address=address)
        else:
            # A local Ray instance, one CPU per env runner plus the driver's learner.
            ray.init(num_cpus=max(2, env_runners + 1), include_dashboard=False)
    config = build_config(
        env_id, env_runners, envs_per_runner, rollout_steps, seed, num_epochs, env_config
    )
    algo = config.build_algo()
    history = []
    try:
        for i in range(iterations):
            t0 = time.perf_counter()
            result = algo.train()
            it = iteration_summary(result, time.perf_counter() - t0)
            history.append(it)
            if not quiet:
                ret = it["episode_return_mean"]
                print(
                    f"iteration {i + 1}/{iterations}: {it['env_steps']} env steps in "
                    f"{it['wall_seconds']:.1f} s ({it['steps_per_second']:.0f} steps/s), "
                    f"episode return {'n/a' if ret is None else f'{ret:.1f}'}",
                    flush=True,
                )
        summary = {
            "env_id": env_id,
            "env_runners": env_runners,
            "envs_per_runner": envs_per_runner,
            "iterations": history,
            "machine": platform.processor() or platform.machine(),
            "versions": {"ray": ray.__version__, "python": platform.python_version()},
        }
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
            algo.save_to_path(str((out / "checkpoint").resolve()))
            (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
        return summary
    finally:
        algo.stop()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--env", default="DiffDriveGains-v0", help="DiffDriveGains-v0 or DiffDriveWheels-v0"
    )
    p.add_argument("--env-runners", type=int, default=2, help="remote env runners (Ray actors)")
    p.add_argument("--envs-per-runner", type=int, default=16, help="sub-environments per runner")
    p.add_argument("--rollout-steps", type=int, default=256, help="steps per sub-env and iteration")
    p.add_argument("--iterations", type=int, default=100)
    p.add_argument("--epochs", type=int, default=10, help="SGD epochs per iteration")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--address", help="Ray cluster address (e.g. auto, or HEAD_IP:6379)")
    p.add_argument("--out", help="run directory for the checkpoint and summary.json")
    args = p.parse_args(argv)
    for name in ("env_runners", "envs_per_runner", "rollout_steps", "iterations", "epochs"):
        v, low = getattr(args, name), 0 if name == "env_runners" else 1
        if v < low:
            flag = "--" + name.replace("_", "-")
            print(f"rllib_ppo: error: {flag} must be >= {low}, got {v}", file=sys.stderr)
            return 2
    try:
        train(
            args.env,
            args.env_runners,
            args.envs_per_runner,
            args.iterations,
            out=Path(args.out) if args.out else None,
            address=args.address,
            seed=args.seed,
            rollout_steps=args.rollout_steps,
            num_epochs=args.epochs,
        )
    except ValueError as e:
        print(f"rllib_ppo: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

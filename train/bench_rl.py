"""Training throughput of RLlib's env runners beside stable-baselines3, same environment and
PPO settings on both sides (``DiffDriveGains-v0`` on ``random_tracks``, a 64x64 network,
minibatch 512, 16 sub-environments per sampler, 256 steps each per iteration: the settings
of the first shipped ``ppo_gains``, kept so that the figures stay comparable).

    python -m train.bench_rl sb3 --out results/bench_rl_sb3.json           # in .venv
    python -m train.bench_rl rllib --out results/bench_rl_rllib.json       # in .venv-rllib
    python -m train.bench_rl table results/bench_rl_sb3.json results/bench_rl_rllib.json

or all three with ``bash scripts/bench_rl.sh``. Each run trains ``--iterations`` PPO
iterations after one warm-up iteration; per iteration it records the env steps collected,
the sampling time (SB3: the rollout collection; RLlib: the driver's wall time gathering the
batch from its env runners) and the iteration's wall time (sampling + 10 epochs of SGD).
Figures are medians over all measured iterations of ``--runs`` runs, with torch at one
thread per process.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

from diffsim_env.bench import machine as bench_machine

ENV_ID = "DiffDriveGains-v0"
ENV_KWARGS = {"problem": "random_tracks", "decision_ticks": 10, "reward_scale": 100.0}


def machine() -> str:
    """The CPU and core count, from the same reading as ``diffsim bench``."""
    m = bench_machine()
    return f"{m['cpu']}, {m['cores']} cores"


def bench_sb3(runs: int, iterations: int, num_envs: int = 16) -> dict[str, Any]:
    import stable_baselines3 as sb3
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecNormalize

    from diffsim_env.sb3 import DiffDriveVecEnv

    torch.set_num_threads(1)

    class Timer(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.marks: list[tuple[str, float, int]] = []

        def _on_rollout_start(self) -> None:
            self.marks.append(("start", time.perf_counter(), self.num_timesteps))

        def _on_rollout_end(self) -> None:
            self.marks.append(("end", time.perf_counter(), self.num_timesteps))

        def _on_step(self) -> bool:
            return True

    rows = []
    for run in range(runs):
        venv = VecNormalize(
            DiffDriveVecEnv(ENV_ID, num_envs=num_envs, seed=run, **ENV_KWARGS),
            gamma=0.99,
            clip_obs=10.0,
        )
        model = sb3.PPO(
            "MlpPolicy",
            venv,
            n_steps=256,
            batch_size=512,
            n_epochs=10,
            learning_rate=3e-4,
            gamma=0.99,
            gae_lambda=0.95,
            clip_range=0.2,
            policy_kwargs={"net_arch": [64, 64], "log_std_init": -1.0},
            seed=run,
            device="cpu",
            verbose=0,
        )
        timer = Timer()
        model.learn(total_timesteps=(iterations + 1) * num_envs * 256, callback=timer)
        t_end = time.perf_counter()
        starts = [m for m in timer.marks if m[0] == "start"]
        ends = [m for m in timer.marks if m[0] == "end"]
        for i in range(1, len(ends)):  # iteration 0 is the warm-up
            steps = ends[i][2] - starts[i][2]
            nxt = starts[i + 1][1] if i + 1 < len(starts) else t_end
            rows.append(
                {
                    "run": run,
                    "env_steps": steps,
                    "sampling_seconds": ends[i][1] - starts[i][1],
                    "wall_seconds": nxt - starts[i][1],
                }
            )
        venv.close()
    return {
        "library": "stable-baselines3",
        "version": sb3.__version__,
        "setup": f"PPO, DiffDriveVecEnv x{num_envs} in the training process",
        "samplers": 1,
        "envs_per_sampler": num_envs,
        "iterations": rows,
    }


def same_settings(config: Any) -> Any:
    """An RLlib ``PPOConfig`` with the environment and PPO settings of ``bench_sb3`` (which
    may differ from the shipped model's, read by ``build_config``)."""
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    config.env_config = dict(ENV_KWARGS)  # .environment() would merge it with the preset's
    return config.training(
        lr=3e-4, gamma=0.99, lambda_=0.95, clip_param=0.2, minibatch_size=512
    ).rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[64, 64]))


def bench_rllib(runs: int, iterations: int, env_runners: list[int], num_envs: int = 16):
    import ray
    import torch

    from train.rllib_ppo import build_config, iteration_summary

    torch.set_num_threads(1)

    out = []
    for n in env_runners:
        rows = []
        for run in range(runs):
            ray.init(num_cpus=max(2, n + 1), include_dashboard=False, log_to_driver=False)
            try:
                algo = same_settings(
                    build_config(f"diffsim_env:{ENV_ID}", n, num_envs, 256, seed=run)
                ).build_algo()
                for i in range(iterations + 1):
                    t0 = time.perf_counter()
                    res = algo.train()
                    it = iteration_summary(res, time.perf_counter() - t0)
                    if i > 0:  # iteration 0 is the warm-up
                        rows.append({"run": run, **it})
                algo.stop()
            finally:
                ray.shutdown()
        out.append(
            {
                "library": "RLlib",
                "version": ray.__version__,
                "setup": (
                    f"PPO (new API stack), {n} remote env runners x DiffDriveVectorEnv({num_envs})"
                    if n
                    else f"PPO (new API stack), sampling on the driver, DiffDriveVectorEnv({num_envs})"
                ),
                "samplers": max(1, n),
                "envs_per_sampler": num_envs,
                "iterations": rows,
            }
        )
    return out


def medians(entry: dict[str, Any]) -> dict[str, float]:
    it = entry["iterations"]
    return {
        "sampling": statistics.median(r["env_steps"] / r["sampling_seconds"] for r in it),
        "total": statistics.median(r["env_steps"] / r["wall_seconds"] for r in it),
        "n": len(it),
    }


def table(paths: list[str]) -> str:
    entries = []
    meta = {}
    for p in paths:
        d = json.loads(Path(p).read_text())
        meta.setdefault("machine", d["machine"])
        entries += d["results"]
    base = next(e for e in entries if e["library"] == "stable-baselines3")
    b = medians(base)
    lines = [
        "| trainer | env steps/s while sampling | ratio to SB3 | env steps/s, whole iteration (sampling + SGD) | ratio to SB3 |",
        "|---|---|---|---|---|",
    ]
    for e in entries:
        m = medians(e)
        lines.append(
            f"| {e['library']} {e['version']}: {e['setup']} | {m['sampling']:,.0f} | "
            f"{m['sampling'] / b['sampling']:.2f}x | {m['total']:,.0f} | {m['total'] / b['total']:.2f}x |"
        )
    n = {medians(e)["n"] for e in entries}
    lines.append("")
    lines.append(
        f"Machine: {meta['machine']}; medians of {'/'.join(str(x) for x in sorted(n))} "
        "measured iterations (after a warm-up iteration per run), torch at one thread."
    )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    sub = p.add_subparsers(dest="cmd", required=True)
    for name in ("sb3", "rllib"):
        s = sub.add_parser(name)
        s.add_argument("--runs", type=int, default=3)
        s.add_argument("--iterations", type=int, default=5, help="measured iterations per run")
        s.add_argument("--out", required=True)
        if name == "rllib":
            s.add_argument("--env-runners", type=int, nargs="+", default=[0, 2])
    t = sub.add_parser("table")
    t.add_argument("files", nargs="+")
    args = p.parse_args(argv)
    if args.cmd == "table":
        print(table(args.files))
        return 0
    if args.cmd == "sb3":
        results = [bench_sb3(args.runs, args.iterations)]
    else:
        results = bench_rllib(args.runs, args.iterations, args.env_runners)
    doc = {"machine": machine(), "python": platform.python_version(), "results": results}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(doc, indent=2, default=float))
    for r in results:
        m = medians(r)
        print(
            f"{r['library']} ({r['setup']}): {m['sampling']:,.0f} env steps/s sampling, "
            f"{m['total']:,.0f} whole iteration",
            file=sys.stderr,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Training throughput end to end: environment steps per second of whole training iterations,
and the environment's share of the time.

- ``sb3``: stable-baselines3 PPO at the shipped configuration ``train/configs/ppo_wheels.yaml``
  (16 environments through ``DiffDriveVecEnv``, ``VecNormalize``, n_steps 512, 10 epochs,
  torch at ``--sb3-threads``, 1 by default); the environment's share is the time inside
  ``DiffDriveVecEnv.step_wait``/``reset``.
- ``lean``: a minimal PPO loop (MLP 64x64, Gaussian policy, GAE, 4 epochs of 4 minibatches)
  over ``gymnasium.make_vec("diffsim_env:DiffDriveWheels-v0", num_envs=N)`` with ``copy=False``,
  torch at one thread; the share is the time inside ``envs.step``.

    python scripts/bench_train.py --iterations 3
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import gymnasium as gym
import torch

ROOT = Path(__file__).resolve().parents[1]


def bench_sb3(iterations: int, threads: int) -> dict[str, float]:
    """SB3 PPO at the shipped config for ``iterations`` rollout+update iterations (torch at
    ``--sb3-threads``)."""
    sys.path.insert(0, str(ROOT))
    from stable_baselines3.common.vec_env import VecEnvWrapper, VecNormalize

    from train.train import build_model, load_config, make_venv

    torch.set_num_threads(threads)
    cfg = load_config(ROOT / "train/configs/ppo_wheels.yaml")

    class Timed(VecEnvWrapper):
        """The time spent in the wrapped VecEnv."""

        def __init__(self, venv):
            super().__init__(venv)
            self.seconds = 0.0

        def reset(self):
            t = time.perf_counter()
            out = self.venv.reset()
            self.seconds += time.perf_counter() - t
            return out

        def step_wait(self):
            t = time.perf_counter()
            out = self.venv.step_wait()
            self.seconds += time.perf_counter() - t
            return out

    timed = Timed(make_venv(cfg))
    venv = VecNormalize(timed, **cfg["vecnormalize"])
    model = build_model(cfg, venv, None)
    per_iter = int(cfg["hyperparams"]["n_steps"]) * int(cfg["num_envs"])
    model.learn(per_iter)  # warm-up iteration (not counted)
    timed.seconds = 0.0
    t0 = time.perf_counter()
    model.learn(per_iter * iterations, reset_num_timesteps=False)
    wall = time.perf_counter() - t0
    return {
        "steps_per_s": per_iter * iterations / wall,
        "env_share": timed.seconds / wall,
        "env_steps_per_s": per_iter * iterations / timed.seconds,
    }


class Agent(torch.nn.Module):
    def __init__(self, obs_dim: int, act_dim: int):
        super().__init__()

        def mlp(out: int) -> torch.nn.Sequential:
            return torch.nn.Sequential(
                torch.nn.Linear(obs_dim, 64),
                torch.nn.Tanh(),
                torch.nn.Linear(64, 64),
                torch.nn.Tanh(),
                torch.nn.Linear(64, out),
            )

        self.pi, self.v = mlp(act_dim), mlp(1)
        self.log_std = torch.nn.Parameter(torch.full((act_dim,), -1.0))

    def dist(self, obs: torch.Tensor) -> torch.distributions.Normal:
        return torch.distributions.Normal(self.pi(obs), self.log_std.exp())


def bench_lean(n: int, iterations: int, horizon: int = 32) -> dict[str, float]:
    """A lean PPO loop on ``n`` environments: ``horizon`` steps per iteration, then 4 epochs."""
    torch.set_num_threads(1)
    torch.manual_seed(0)
    envs = gym.make_vec(
        "diffsim_env:DiffDriveWheels-v0",
        num_envs=n,
        vectorization_mode="vector_entry_point",
        problem="random_tracks",
        decision_ticks=2,
        copy=False,
    )
    d, a = envs.single_observation_space.shape[0], envs.single_action_space.shape[0]
    agent = Agent(d, a)
    opt = torch.optim.Adam(agent.parameters(), lr=3e-4)
    obs_buf = torch.zeros(horizon, n, d)
    act_buf = torch.zeros(horizon, n, a)
    logp_buf = torch.zeros(horizon, n)
    rew_buf = torch.zeros(horizon, n)
    done_buf = torch.zeros(horizon, n)
    val_buf = torch.zeros(horizon + 1, n)
    obs_np, _ = envs.reset(seed=0)
    obs = torch.from_numpy(obs_np)  # a view of the env's own buffer (copy=False)
    env_s, total_s, steps = 0.0, 0.0, 0
    for it in range(iterations + 1):
        t_iter = time.perf_counter()
        t_env = 0.0
        with torch.no_grad():
            for t in range(horizon):
                obs_buf[t].copy_(obs)
                dist = agent.dist(obs_buf[t])
                act = dist.sample()
                logp_buf[t] = dist.log_prob(act).sum(-1)
                val_buf[t] = agent.v(obs_buf[t]).squeeze(-1)
                act_buf[t] = act
                t0 = time.perf_counter()
                obs_np, rew, term, trunc, _ = envs.step(act.clamp(-1, 1).numpy())
                t_env += time.perf_counter() - t0
                rew_buf[t] = torch.from_numpy(rew)
                done_buf[t] = torch.from_numpy(term | trunc)
            val_buf[horizon] = agent.v(obs).squeeze(-1)
            adv = torch.zeros(horizon, n)
            last = torch.zeros(n)
            for t in reversed(range(horizon)):
                nonterm = 1.0 - done_buf[t]
                delta = rew_buf[t] + 0.99 * val_buf[t + 1] * nonterm - val_buf[t]
                last = delta + 0.99 * 0.95 * nonterm * last
                adv[t] = last
            ret = adv + val_buf[:horizon]
        b_obs, b_act = obs_buf.reshape(-1, d), act_buf.reshape(-1, a)
        b_logp, b_adv, b_ret = logp_buf.reshape(-1), adv.reshape(-1), ret.reshape(-1)
        b_adv = (b_adv - b_adv.mean()) / (b_adv.std() + 1e-8)
        size = horizon * n
        for _ in range(4):
            perm = torch.randperm(size)
            for mb in perm.split(size // 4):
                dist = agent.dist(b_obs[mb])
                ratio = (dist.log_prob(b_act[mb]).sum(-1) - b_logp[mb]).exp()
                pg = -torch.min(ratio * b_adv[mb], ratio.clamp(0.8, 1.2) * b_adv[mb]).mean()
                vf = (agent.v(b_obs[mb]).squeeze(-1) - b_ret[mb]).pow(2).mean()
                opt.zero_grad()
                (pg + 0.5 * vf).backward()
                opt.step()
        if it > 0:  # the first iteration is a warm-up
            total_s += time.perf_counter() - t_iter
            env_s += t_env
            steps += size
    return {
        "steps_per_s": steps / total_s,
        "env_share": env_s / total_s,
        "env_steps_per_s": steps / env_s,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--iterations", type=int, default=3)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--lean-envs", type=int, default=1024)
    ap.add_argument("--only", choices=["sb3", "lean"])
    ap.add_argument("--sb3-threads", type=int, default=1)
    a = ap.parse_args()
    print(f"# {os.cpu_count()} CPUs, load average {os.getloadavg()}, torch {torch.__version__}")
    runs: dict[str, list[dict[str, float]]] = {"sb3": [], "lean": []}
    for r in range(a.repeats):
        if a.only != "lean":
            runs["sb3"].append(bench_sb3(a.iterations, a.sb3_threads))
        if a.only != "sb3":
            runs["lean"].append(bench_lean(a.lean_envs, a.iterations))
        print(f"# repeat {r + 1}/{a.repeats}, load average {os.getloadavg()}", flush=True)
    print("\n| loop | steps/s of training | env share | env alone, steps/s |")
    print("|---|---|---|---|")
    names = {
        "sb3": f"SB3 PPO, ppo_wheels.yaml (16 envs), torch {a.sb3_threads} thread(s)",
        "lean": f"lean PPO, {a.lean_envs} envs, torch 1 thread",
    }
    for key, rs in runs.items():
        if not rs:
            continue
        med = {k: statistics.median(r[k] for r in rs) for k in rs[0]}
        print(
            f"| {names[key]} | {med['steps_per_s']:,.0f} | {100 * med['env_share']:.0f}% "
            f"| {med['env_steps_per_s']:,.0f} |"
        )


if __name__ == "__main__":
    main()

"""``diffsim bench``: throughput of the core, the environments and the batch engine, measured
side by side with Gymnasium's CartPole in one run (medians of several repeats).

Measured:
1. core ticks per second (the default problem, EKF) on one core and on all cores, through
   ``batch_rollout`` (whole episodes in Rust);
2. ``gymnasium.make("diffsim_env:DiffDriveWheels-v0")`` against ``gymnasium.make("CartPole-v1")``
   steps per second, both with their default wrappers, random actions drawn in advance;
3. the native vector env at N = 64, 1024 and 8192 against
   ``gymnasium.make_vec("CartPole-v1", num_envs=N, vectorization_mode="vector_entry_point")``;
4. ``batch_rollout`` ticks per second for 64 gain rows x 64 seeds;
5. a soak run of the vector env (10 million steps by default) with the resident memory sampled.
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import diffsim_env
from diffsim_env.logs import strict_json
from diffsim_env.vector import batch_rollout

#: Targets of the benchmark issue, as same-run ratios or absolute rates.
TARGETS = {
    "single_env_vs_cartpole": 3.0,
    "vector_1024_vs_cartpole": 3.0,
    "vector_8192_vs_cartpole": 2.0,
    "core_ticks_per_s_one_core": 10e6,
    "batch_rollout_ticks_per_s": 10e6,
}


def machine() -> dict[str, Any]:
    """What the benchmark ran on."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "gymnasium": gym.__version__,
        "diffsim": diffsim_env.__version__,
        "platform": platform.platform(),
    }


def rss_mib() -> float:
    """Resident memory of this process (MiB)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _median_rate(fn: Callable[[], float], repeats: int) -> tuple[float, list[float]]:
    rates = [fn() for _ in range(repeats)]
    return statistics.median(rates), rates


def _seconds_of_random_steps(env: Any, steps: int, seed: int, reset_at_end: bool) -> float:
    """Seconds ``env`` takes for ``steps`` random actions drawn in advance (seeded by
    ``seed``), from a reset with ``seed``; then the env is closed. ``reset_at_end``: reset
    after each episode's end (a single env; a vector env resets its own)."""
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(steps)]
    env.reset(seed=seed)
    step = env.step
    t0 = time.perf_counter()
    if reset_at_end:
        for a in actions:
            _, _, term, trunc, _ = step(a)
            if term or trunc:
                env.reset()
    else:
        for a in actions:
            step(a)
    dt = time.perf_counter() - t0
    env.close()
    return dt


def single_env_rate(env_id: str, steps: int, seed: int = 0) -> float:
    """Steps per second of ``gymnasium.make(env_id)`` with random actions drawn in advance."""
    return steps / _seconds_of_random_steps(gym.make(env_id), steps, seed, reset_at_end=True)


def vector_env_rate(env_id: str, num_envs: int, steps: int, seed: int = 0, **kwargs: Any) -> float:
    """Sub-environment steps per second of ``gymnasium.make_vec(env_id, num_envs)``."""
    envs = gym.make_vec(env_id, num_envs=num_envs, **kwargs)
    return num_envs * steps / _seconds_of_random_steps(envs, steps, seed, reset_at_end=False)


def rollout_rate(problem: Any, rows: int, seeds: int, threads: int | None) -> float:
    """Ticks per second of ``batch_rollout`` over ``rows`` gain rows x ``seeds`` seeds."""
    g0 = np.array(problem.gains)
    gains = g0 * np.linspace(0.8, 1.2, rows)[:, None]
    s = np.arange(seeds)
    t0 = time.perf_counter()
    out = batch_rollout(problem, gains, s, threads=threads)
    dt = time.perf_counter() - t0
    return float(out["ticks"].sum()) / dt


def soak(num_envs: int, total_steps: int, samples: int = 50) -> dict[str, Any]:
    """Run the vector env for ``total_steps`` sub-environment steps, sampling resident memory."""
    envs = gym.make_vec("diffsim_env:DiffDriveWheels-v0", num_envs=num_envs)
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(16, num_envs, 2)).astype(np.float32)
    n_steps = -(-total_steps // num_envs)
    every = max(1, n_steps // samples)
    rss = []
    t0 = time.perf_counter()
    for i in range(n_steps):
        envs.step(actions[i % 16])
        if i % every == 0 or i == n_steps - 1:
            rss.append(round(rss_mib(), 2))
    dt = time.perf_counter() - t0
    envs.close()
    warm = rss[len(rss) // 10 :] or rss
    return {
        "num_envs": num_envs,
        "env_steps": n_steps * num_envs,
        "seconds": dt,
        "rss_mib_first": rss[0],
        "rss_mib_last": rss[-1],
        "rss_mib_max": max(rss),
        "rss_mib_growth_after_warmup": warm[-1] - warm[0],
        "rss_mib_samples": rss,
    }


def run(
    repeats: int = 5,
    quick: bool = False,
    soak_steps: int = 10_000_000,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """All measurements; ``quick`` shrinks every workload (for tests, not for figures)."""
    say = progress or (lambda _msg: None)
    scale = 0.05 if quick else 1.0
    problem = diffsim_env.load_problem("empty")
    res: dict[str, Any] = {"machine": machine(), "repeats": repeats, "quick": quick}

    say("core ticks/s")
    m1, r1 = _median_rate(lambda: rollout_rate(problem, 4, max(2, int(64 * scale)), 1), repeats)
    mall, rall = _median_rate(
        lambda: rollout_rate(problem, 8, max(2, int(128 * scale)), None), repeats
    )
    res["core"] = {
        "ticks_per_s_one_core": m1,
        "ticks_per_s_all_cores": mall,
        "runs_one_core": r1,
        "runs_all_cores": rall,
    }

    say("single env vs CartPole")
    steps = max(500, int(40_000 * scale))
    ours, cart, ratios = [], [], []
    for _ in range(repeats):
        a = single_env_rate("diffsim_env:DiffDriveWheels-v0", steps)
        b = single_env_rate("CartPole-v1", steps)
        ours.append(a)
        cart.append(b)
        ratios.append(a / b)
    res["single_env"] = {
        "diffsim_steps_per_s": statistics.median(ours),
        "cartpole_steps_per_s": statistics.median(cart),
        "ratio": statistics.median(ratios),
        "ratios": ratios,
    }

    res["vector_env"] = {}
    for n in (64, 1024, 8192):
        say(f"vector env N={n}")
        steps = max(5, int(min(4000, 2_000_000 // n) * scale))
        ours, cart, ratios = [], [], []
        for _ in range(repeats):
            a = vector_env_rate("diffsim_env:DiffDriveWheels-v0", n, steps)
            b = vector_env_rate("CartPole-v1", n, steps, vectorization_mode="vector_entry_point")
            ours.append(a)
            cart.append(b)
            ratios.append(a / b)
        res["vector_env"][str(n)] = {
            "diffsim_steps_per_s": statistics.median(ours),
            "cartpole_steps_per_s": statistics.median(cart),
            "ratio": statistics.median(ratios),
            "ratios": ratios,
            "steps_per_run": steps,
        }

    say("batch_rollout 64 x 64")
    rows = seeds = 64 if not quick else 8
    mr, rr = _median_rate(lambda: rollout_rate(problem, rows, seeds, None), repeats)
    res["batch_rollout"] = {"rows": rows, "seeds": seeds, "ticks_per_s": mr, "runs": rr}

    say(f"soak ({soak_steps:,} vector steps)")
    res["soak"] = soak(8192 if not quick else 64, soak_steps if not quick else 20_000)

    achieved = {
        "single_env_vs_cartpole": res["single_env"]["ratio"],
        "vector_1024_vs_cartpole": res["vector_env"]["1024"]["ratio"],
        "vector_8192_vs_cartpole": res["vector_env"]["8192"]["ratio"],
        "core_ticks_per_s_one_core": res["core"]["ticks_per_s_one_core"],
        "batch_rollout_ticks_per_s": res["batch_rollout"]["ticks_per_s"],
    }
    res["targets"] = {
        k: {"target": TARGETS[k], "achieved": v, "met": v >= TARGETS[k]}
        for k, v in achieved.items()
    }
    return res


def table(res: dict[str, Any]) -> str:
    """The results as a Markdown table."""

    def m(x: float) -> str:
        return f"{x / 1e6:.2f} M/s"

    rows = [
        "| measurement | diffsim | CartPole-v1 | ratio | target |",
        "|---|---|---|---|---|",
        f"| core ticks/s, one core (EKF, default problem) | {m(res['core']['ticks_per_s_one_core'])} | | | >= 10 M/s |",
        f"| core ticks/s, all cores | {m(res['core']['ticks_per_s_all_cores'])} | | | |",
        f"| single env steps/s (gymnasium.make) | {m(res['single_env']['diffsim_steps_per_s'])} | "
        f"{m(res['single_env']['cartpole_steps_per_s'])} | {res['single_env']['ratio']:.2f}x | >= 3x |",
    ]
    for n, want in (("64", ""), ("1024", ">= 3x"), ("8192", ">= 2x")):
        v = res["vector_env"][n]
        rows.append(
            f"| vector env N={n} steps/s | {m(v['diffsim_steps_per_s'])} | "
            f"{m(v['cartpole_steps_per_s'])} | {v['ratio']:.2f}x | {want} |"
        )
    br = res["batch_rollout"]
    rows.append(
        f"| batch_rollout {br['rows']}x{br['seeds']} ticks/s | {m(br['ticks_per_s'])} | | | >= 10 M/s |"
    )
    s = res["soak"]
    rows.append(
        f"| soak: {s['env_steps']:,} vector steps in {s['seconds']:.0f} s | RSS {s['rss_mib_first']:.0f} -> "
        f"{s['rss_mib_last']:.0f} MiB (max {s['rss_mib_max']:.0f}, growth after warm-up "
        f"{s['rss_mib_growth_after_warmup']:+.1f}) | | | flat |"
    )
    mach = res["machine"]
    rows.append("")
    rows.append(
        f"Machine: {mach['cpu']}, {mach['cores']} cores; Python {mach['python']}, numpy "
        f"{mach['numpy']}, gymnasium {mach['gymnasium']}; medians of {res['repeats']} runs."
    )
    return "\n".join(rows)


def write(res: dict[str, Any], path: str | os.PathLike) -> None:
    """Write the results as JSON (atomically)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(strict_json(res))
    os.replace(tmp, path)

"""Train a stable-baselines3 agent on a diffsim environment from a run config.

    diffsim train CONFIG [--timesteps N] [--out DIR] [--seed S]
    python -m diffsim_env.train CONFIG ...      (the same; in a clone also python -m train.train)

``CONFIG`` is a run config file, or the name of a bundled model (``ppo_gains``,
``sac_residual``, ...: ``diffsim_env.bundled_models()``), whose ``config.yaml`` is the config
it was trained with. Needs the ``train`` extra (``pip install "diffsim-env[train]"``).

A run config (YAML) names the algorithm (PPO or SAC), the environment id and its keyword
arguments, the number of native vector sub-environments, VecNormalize settings, the
algorithm's hyperparameters and the total timesteps. The run directory (default
``runs/<config name>``) gets:

- ``model.zip``: the final model; ``vecnormalize.pkl``: the observation/reward statistics;
- ``config.yaml``: the config as run (with overrides), the command, wall time and versions;
- ``checkpoints/``: periodic checkpoints; ``tb/``: TensorBoard logs;
- ``curve.csv`` and ``curve.png``: the learning curve, the mean episode ``tracking_cost`` of
  the deterministic policy on ``eval_episodes`` validation tasks (seeds from ``eval_seed``,
  far from the training seeds and from the seeds of the published evaluations) every
  ``eval_every`` steps, with the problem's gains and its tuned counterpart on the same tasks.
  With ``keep_best`` (default) the model of the best point is the one saved as ``model.zip``.

``max_minutes: M`` stops training after ``M`` minutes of wall time (the learning curve's
points included), before ``total_timesteps`` if need be.
``zero_init_action: true`` zeroes the policy's last layer, so that a gain or residual policy
starts as exactly the controller it refines (action 0).
``actor_warmup_steps: N`` (SAC only) trains the critics alone for the first ``N`` steps (the
actor's learning rate is 0): a zero-initialized residual policy then stays the controller it
refines until the critics can tell a better action from a worse one, instead of following
the gradient of untrained critics away from it. ``actor_lr_scale: f`` (SAC only) sets the
actor's learning rate to ``f`` times the critics'.

``diffsim evaluate --model RUN_DIR/model.zip`` reads ``config.yaml`` and ``vecnormalize.pkl``
beside the model.
"""

from __future__ import annotations

import argparse
import importlib.util
import platform
import shlex
import sys
import time
from pathlib import Path
from typing import Any

ALGOS = ("PPO", "SAC")
#: First seed of the learning curve's validation tasks. Training episodes draw their seeds
#: from splitmix64 of the sub-environment seeds (0 .. num_envs - 1); the README's evaluations
#: use seeds from 7 * 10**9.
EVAL_SEED0 = 3_000_000_000


def load_config(path: str | Path) -> dict[str, Any]:
    """A run config, checked for the keys every run needs. ``path`` may also name a bundled
    model: its ``config.yaml`` (without the record of its run, ``trained``)."""
    import yaml

    from diffsim_env.problem import bundled_models, model_path

    if not Path(path).exists() and str(path) in bundled_models():
        cfg = yaml.safe_load(model_path(str(path)).with_name("config.yaml").read_text())
        cfg.pop("trained", None)
        return _checked(cfg, path)
    return _checked(yaml.safe_load(Path(path).read_text()), path)


def _checked(cfg: Any, path: str | Path) -> dict[str, Any]:
    """``cfg`` with its defaults, checked for the keys every run needs."""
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
    cfg.setdefault("eval_every", max(1, int(cfg["total_timesteps"]) // 20))
    cfg.setdefault("eval_episodes", 64)
    cfg.setdefault("eval_seed", EVAL_SEED0)
    cfg.setdefault("keep_best", True)
    cfg.setdefault("zero_init_action", False)
    cfg.setdefault("max_minutes", None)
    cfg.setdefault("actor_warmup_steps", 0)
    cfg.setdefault("actor_lr_scale", 1.0)
    cfg.setdefault("critic_layer_norm", False)

    def check(key: str, ok: Any, what: str, integer: bool = False) -> None:
        v = cfg[key]
        kinds = int if integer else int | float
        if isinstance(v, bool) or not isinstance(v, kinds) or not ok(v):
            raise ValueError(f"{path}: {key} must be {what}, got {v!r}")

    if cfg["max_minutes"] is not None:
        check("max_minutes", lambda v: v > 0, "a number > 0")
    for key in ("eval_every", "eval_episodes"):
        check(key, lambda v: v >= 1, "an integer >= 1", integer=True)
    check("actor_warmup_steps", lambda v: v >= 0, "an integer >= 0", integer=True)
    check("actor_lr_scale", lambda v: v > 0, "a number > 0")
    if not isinstance(cfg["critic_layer_norm"], bool):
        raise ValueError(f"{path}: critic_layer_norm must be true or false")
    for key, default in (
        ("actor_warmup_steps", 0),
        ("actor_lr_scale", 1.0),
        ("critic_layer_norm", False),
    ):
        if cfg[key] != default and cfg["algo"] != "SAC":
            raise ValueError(f"{path}: {key} is for SAC only, algo is {cfg['algo']!r}")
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


def schedule(name: str, value: Any) -> Any:
    """A number, or ``"lin_X"`` (rl-zoo3's notation): from ``X`` at the start down to 0 at
    the end of training, linear in the progress."""
    if not isinstance(value, str):
        return value
    head, _, x = value.partition("_")
    try:
        if head != "lin":
            raise ValueError
        start = float(x)
    except ValueError:
        raise ValueError(
            f"hyperparams.{name}: expected a number or 'lin_X', got {value!r}"
        ) from None
    return lambda progress_remaining: progress_remaining * start


def _actor_lr_sac(base: type, warmup: int, scale: float) -> type:
    """``base`` (SB3's SAC) whose actor learns only after ``warmup`` steps, at ``scale`` times
    the learning rate. The saved model is a plain SAC model (SB3 stores the policy, not the
    algorithm class)."""

    class ActorLrSAC(base):  # type: ignore[misc, valid-type]
        def _update_learning_rate(self, optimizers: Any) -> None:
            super()._update_learning_rate(optimizers)
            f = 0.0 if self.num_timesteps < warmup else scale
            for group in self.actor.optimizer.param_groups:
                group["lr"] *= f

    return ActorLrSAC


def build_model(cfg: dict[str, Any], venv: Any, tb_dir: str | None) -> Any:
    """The algorithm of ``cfg`` on ``venv``."""
    import stable_baselines3 as sb3

    hp = dict(cfg["hyperparams"])
    policy_kwargs = hp.pop("policy_kwargs", None)
    for key in ("learning_rate", "clip_range"):
        if key in hp:
            hp[key] = schedule(key, hp[key])
    algo = getattr(sb3, cfg["algo"])
    warmup, scale = int(cfg["actor_warmup_steps"]), float(cfg["actor_lr_scale"])
    if warmup or scale != 1.0:
        algo = _actor_lr_sac(sb3.SAC, warmup, scale)
    policy: Any = "MlpPolicy"
    if cfg["critic_layer_norm"]:
        from diffsim_env.sb3 import LayerNormSACPolicy

        policy = LayerNormSACPolicy
    model = algo(
        policy,
        venv,
        seed=int(cfg["seed"]),
        tensorboard_log=tb_dir,
        policy_kwargs=policy_kwargs,
        verbose=0,
        device="cpu",
        **hp,
    )
    if cfg.get("zero_init_action"):
        # The policy's mean action starts at exactly 0: a gain or residual policy starts as
        # the controller it refines (residual policy learning's zero initialization).
        import torch

        layer = model.actor.mu if cfg["algo"] == "SAC" else model.policy.action_net
        if not isinstance(layer, torch.nn.Linear):  # SAC with gSDE: Linear, then Hardtanh
            layer = next(m for m in layer.modules() if isinstance(m, torch.nn.Linear))
        with torch.no_grad():
            layer.weight.zero_()
            layer.bias.zero_()
    return model


def curve_callback(cfg: dict[str, Any], out: Path, t0: float) -> Any:
    """An SB3 callback that evaluates the policy on the validation tasks every
    ``eval_every`` steps, writes ``curve.csv`` and keeps the best model in ``out/best/``."""
    import numpy as np
    from stable_baselines3.common.callbacks import BaseCallback

    from diffsim_env.evaluate import Policy, run_policy

    every, episodes, seed = int(cfg["eval_every"]), int(cfg["eval_episodes"]), int(cfg["eval_seed"])
    limit = None if cfg["max_minutes"] is None else 60.0 * float(cfg["max_minutes"])

    class Curve(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.rows: list[tuple[int, float, float]] = []
            self.next = 0
            self.best = float("inf")
            self.best_step = -1

        def point(self) -> None:
            venv = self.model.get_env()
            normalize = getattr(venv, "normalize_obs", lambda o: o)
            policy = Policy(self.model, cfg["env_id"], cfg["env_kwargs"], normalize)
            m = run_policy(policy, episodes, seed)
            cost = float(np.mean(m["tracking_cost"]))
            self.rows.append((self.num_timesteps, round(time.perf_counter() - t0, 1), cost))
            if cost < self.best:
                self.best, self.best_step = cost, self.num_timesteps
                (out / "best").mkdir(exist_ok=True)  # SB3 warns when it makes it itself
                self.model.save(out / "best" / "model.zip")
                if hasattr(venv, "save"):
                    venv.save(str(out / "best" / "vecnormalize.pkl"))
            with open(out / "curve.csv", "w") as f:
                f.write("timesteps,wall_seconds,tracking_cost\n")
                f.writelines(f"{n},{w},{c:.8g}\n" for n, w, c in self.rows)

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next:
                self.point()
                self.next = self.num_timesteps + every
            # The time budget: stop (the last point is taken at the end of training).
            return limit is None or time.perf_counter() - t0 < limit

        def _on_training_end(self) -> None:
            if not self.rows or self.rows[-1][0] != self.num_timesteps:
                self.point()

    return Curve()


def baseline_costs(cfg: dict[str, Any]) -> dict[str, float]:
    """Mean tracking_cost of the static controllers of :func:`diffsim_env.evaluate` (the
    problem's gains and its counterpart) on the learning curve's validation tasks."""
    import numpy as np

    from diffsim_env.evaluate import label, run_static, static_controllers

    p, others = static_controllers(cfg["env_kwargs"])
    src = Path(str(cfg["env_kwargs"].get("problem", "empty"))).stem
    controllers = {src: p.to_dict()["controller"], **others}
    seeds = np.arange(int(cfg["eval_episodes"]), dtype=np.uint64) + np.uint64(cfg["eval_seed"])
    runs = run_static(p, controllers, seeds)
    return {label(n, controllers[n]): float(r["tracking_cost"].mean()) for n, r in runs.items()}


def plot_curve(out: Path, title: str, baselines: dict[str, float]) -> None:
    """``curve.png`` from ``curve.csv``, with the static controllers as horizontal lines."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    data = np.loadtxt(out / "curve.csv", delimiter=",", skiprows=1, ndmin=2)
    fig = Figure(figsize=(7, 4.2))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    ax.semilogy(data[:, 0], data[:, 2], "o-", ms=3, label="policy (deterministic)")
    for (name, cost), style in zip(baselines.items(), ("--", ":", "-."), strict=False):
        ax.axhline(cost, color="k", linestyle=style, linewidth=1, label=f"{name}: {cost:.3g}")
    ax.set_xlabel("training steps")
    ax.set_ylabel("mean episode tracking_cost (validation tasks)")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "curve.png", dpi=110)


def train(
    cfg: dict[str, Any], out: Path, progress_bar: bool = True, quiet: bool = False
) -> dict[str, Any]:
    """Train one run; returns the run summary written into ``out/config.yaml``."""
    import stable_baselines3 as sb3
    import torch
    import yaml
    from stable_baselines3.common.callbacks import CheckpointCallback
    from stable_baselines3.common.vec_env import VecNormalize

    import diffsim_env

    # SB3 raises a plain ImportError for its tensorboard log only once training has started.
    if importlib.util.find_spec("tensorboard") is None:
        raise ModuleNotFoundError("No module named 'tensorboard'", name="tensorboard")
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
    curve = curve_callback(cfg, out, t0)
    callbacks.append(curve)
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
    if cfg["keep_best"] and curve.best_step >= 0:
        import shutil

        for f in ("model.zip", "vecnormalize.pkl"):
            if (out / "best" / f).is_file():
                shutil.copyfile(out / "best" / f, out / f)
    baselines = baseline_costs(cfg)
    plot_curve(out, f"{cfg.get('name', '')}: {cfg['algo']} on {cfg['env_id']}", baselines)
    summary = {
        **cfg,
        "trained": {
            "timesteps": int(model.num_timesteps),
            "wall_seconds": round(wall, 1),
            "model_from_step": curve.best_step if cfg["keep_best"] else int(model.num_timesteps),
            "validation_cost": curve.best if cfg["keep_best"] else curve.rows[-1][2],
            "validation_baselines": baselines,
            "command": "diffsim train " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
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


def build_parser(prog: str = "diffsim train") -> argparse.ArgumentParser:
    """The arguments of ``diffsim train`` (and ``python -m diffsim_env.train``)."""
    p = argparse.ArgumentParser(
        prog=prog, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("config", help="run config (YAML) or a bundled model's name, e.g. ppo_gains")
    p.add_argument("--timesteps", type=int, help="override total_timesteps")
    p.add_argument("--num-envs", type=int, help="override num_envs")
    p.add_argument("--seed", type=int, help="override seed")
    p.add_argument("--out", help="run directory (default: runs/<config name>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv: list[str] | None = None) -> int:
    """``diffsim train``: parse ``argv``, train, return the exit status."""
    args = build_parser().parse_args(argv)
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
        print(f"diffsim train: error: {e}", file=sys.stderr)
        return 2
    return 0


def _main_naming_extras(argv: list[str]) -> int:
    """:func:`main`, with a missing optional dependency named by its extra (exit 2)."""
    from diffsim_env.extras import missing_extra

    try:
        return main(argv)
    except ModuleNotFoundError as e:
        if (line := missing_extra(e)) is None:
            raise
        print(f"diffsim train: error: {line}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(_main_naming_extras(sys.argv[1:]))

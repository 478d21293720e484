"""Evaluate a trained policy against static controllers on the same held-out tasks.

``diffsim evaluate --model RUN/model.zip --episodes N --seed S`` (or :func:`evaluate`) runs the
policy on ``N`` episodes with seeds ``S, S+1, ...`` (with a ``randomize:`` problem, ``N``
different tasks), and on the very same tasks through ``batch_rollout``:

- the problem's own controller (``default``: action 0 of a gain or residual policy);
- each baseline (``--baseline NAME_OR_PATH``): the gains of another problem, e.g. the bundled
  ``random_tracks_tuned`` (static gains from ``diffsim tune``) or a ``tuned.yaml`` that
  ``diffsim tune`` wrote, or an MPC problem (run as its own controller on the same tasks). By
  default the problem's bundled family (:func:`default_baselines`): of ``X`` (the untuned
  gains), ``X_tuned`` and ``X_mpc``, every one but the problem itself.

It reports per-metric means with 95% confidence intervals and the share of the mean cost held
by the worst 1% of tasks, and against each controller the paired difference of
``tracking_cost`` (mean, 95% interval, relative change, the median of the per-task relative
differences, share of tasks the policy won), and writes JSON, CSV (seeds as exact integers), a
comparison plot that marks the worst tasks, and a replay of one episode (the PDF and MeshCat
HTML of ``diffsim simulate``). The default is 10,000 tasks: enough that a few hard ones cannot
swing a mean.

Needs stable-baselines3 (the ``train`` extra).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import diffsim_env._core as _core
from diffsim_env._staging import staged_outputs
from diffsim_env.logs import strict_json
from diffsim_env.problem import load_problem, with_randomize
from diffsim_env.stats import mean_ci
from diffsim_env.vector import _KINDS, METRICS, batch_rollout

ENV_IDS = tuple(_KINDS)
#: Default first task seed: far from the training episodes (splitmix64 of the sub-environment
#: seeds), the learning curves' validation tasks (3e9 ..), the tuner's seeds (< 2**32 and
#: 2**40 ..) and every earlier evaluation (7e9 .., 8e9 .. for the bundled-model tests, 11e9 ..),
#: so that neither a policy nor a tuned baseline is scored on its own tasks.
EVAL_SEED0 = 13_000_000_000
#: Tasks evaluated by default.
EVAL_EPISODES = 10_000
#: The tail whose share of the mean cost is reported: the worst 1% of tasks.
TAIL = 0.01


class EvaluationError(ValueError):
    """A bad model, environment or argument."""


def _check_name(name: Any, what: str) -> str:
    """The base name of the outputs (``results/eval_NAME.json`` ...): a plain name, never a
    path (no separator, not ``.`` or ``..``), or an :class:`EvaluationError` naming ``what``."""
    if not isinstance(name, str):
        raise EvaluationError(f"{what}: expected a name, got {type(name).__name__}")
    seps = {"/", os.sep, os.altsep or "/", "\0"}
    if not name or name in (".", "..") or any(c in name for c in seps):
        raise EvaluationError(
            f"{what}: must be a plain name without '/' (not '.' or '..'), got {name!r}"
        )
    return name


def _env_name(env_id: str) -> str:
    name = env_id.split(":")[-1]
    if name not in ENV_IDS:
        raise EvaluationError(
            f"--env: unknown environment id {env_id!r} (expected one of {ENV_IDS})"
        )
    return name


def load_run(model: str | Path) -> tuple[Path, dict[str, Any]]:
    """The model file and the run config beside it (``config.yaml``)."""
    import yaml

    from diffsim_env.problem import bundled_models, model_path

    path = Path(model)
    if not path.exists() and str(model) in bundled_models():
        path = model_path(str(model))  # a bundled model by name, e.g. "ppo_gains"
    if path.is_dir():
        path = path / "model.zip"
    if not path.is_file():
        raise EvaluationError(f"--model: no such model file {str(path)!r}")
    cfg_path = path.parent / "config.yaml"
    if not cfg_path.is_file():
        raise EvaluationError(f"--model: no config.yaml beside {path} (train with `diffsim train`)")
    try:
        cfg = yaml.safe_load(cfg_path.read_text())
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        what = getattr(e, "problem", None) or "parse error"
        raise EvaluationError(f"--model: {cfg_path} is not valid YAML: {what}{where}") from e
    if not isinstance(cfg, dict) or "algo" not in cfg or "env_id" not in cfg:
        raise EvaluationError(f"--model: {cfg_path} is not a run config")
    return path, cfg


def summarize(per_episode: dict[str, np.ndarray]) -> dict[str, Any]:
    """Means (with 95% CI for tracking_cost) and the collision rate. A policy's episode ends
    at a collision, so its metrics cover the ticks before it; the default controller's
    ``batch_rollout`` drives on: compare collision rates before costs."""
    m, lo, hi = mean_ci(per_episode["tracking_cost"])
    fallbacks = np.asarray(per_episode.get("mpc_fallbacks", [0]))
    return {
        "tracking_cost": {"mean": m, "ci95": [lo, hi]},
        "median_tracking_cost": float(np.median(per_episode["tracking_cost"])),
        "worst_1pct_share": tail_share(per_episode["tracking_cost"]),
        "rms_pos": float(np.mean(per_episode["rms_pos"])),
        "rms_heading": float(np.mean(per_episode["rms_heading"])),
        "final_error": float(np.mean(per_episode["final_error"])),
        "collision_rate": float(np.mean(per_episode["collided"])),
        # MPC's ticks that fell back to the geometric law: they change what its cost means.
        "mpc_fallbacks": int(fallbacks.sum()),
        "mpc_fallback_tasks": int((fallbacks > 0).sum()),
    }


def worst_tasks(cost: np.ndarray, tail: float = TAIL) -> np.ndarray:
    """Indices of the worst ``tail`` of tasks (at least one), worst first."""
    k = max(1, round(tail * len(cost)))
    return np.argsort(np.asarray(cost, dtype=float))[::-1][:k]


def tail_share(cost: np.ndarray, tail: float = TAIL) -> float:
    """The share of the mean cost held by the worst ``tail`` of tasks (at least one)."""
    cost = np.asarray(cost, dtype=float)
    total = float(cost.sum())
    return float(cost[worst_tasks(cost, tail)].sum()) / total if total > 0 else 0.0


def paired(policy: np.ndarray, other: np.ndarray, lost: np.ndarray | None = None) -> dict[str, Any]:
    """The paired difference ``policy - other`` of per-task costs: mean with its 95% CI, the
    relative change of the means, the median of the per-task relative differences, the share
    of tasks the policy won, and whether the CI excludes 0 (never with one task). ``lost``:
    tasks the policy lost whatever its cost, the ones where it collided and the other
    controller did not (its cost is a mean over a shorter episode)."""
    diff = policy - other
    dm, dlo, dhi = mean_ci(diff)
    won = diff < 0 if lost is None else (diff < 0) & ~lost
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(other > 0, diff / other, 0.0)
    return {
        "tracking_cost_policy_minus_default": {"mean": dm, "ci95": [dlo, dhi]},
        "relative_change": dm / float(np.mean(other)),
        "median_relative_change": float(np.median(rel)),
        "policy_better_fraction": float(np.mean(won)),
        "significant": bool(diff.size > 1 and (dhi < 0 or dlo > 0)),
    }


def default_baselines(problem: Any) -> list[str]:
    """The bundled counterparts of a problem named by its bundled name or file stem: of the
    family ``X``, ``X_tuned`` (the tuned static gains) and ``X_mpc`` (model-predictive
    control), every bundled one but the problem itself; none for other problems."""
    from diffsim_env.problem import bundled_problems

    if not isinstance(problem, str | Path):
        return []
    stem = Path(str(problem)).stem
    names = bundled_problems()
    base = stem
    for suffix in ("_tuned", "_mpc"):
        if stem.endswith(suffix) and stem[: -len(suffix)] in names:
            base = stem[: -len(suffix)]
    family = [base, f"{base}_tuned", f"{base}_mpc"]
    if stem not in family or len([f for f in family if f in names]) < 2:
        return []
    return [f for f in family if f in names and f != stem]


def baseline_controller(src: str) -> dict[str, Any]:
    """A baseline's static controller: the ``controller`` section of a bundled problem name or
    a problem file, and under ``filter`` the process noise its filter assumes (tuned with the
    law: ``diffsim tune --filter``; the estimator's other settings are the task's)."""
    try:
        d = load_problem(src).to_dict()
    except (ValueError, OSError) as e:
        # load_problem names its argument "problem": here the argument is --baseline.
        raise EvaluationError(f"--baseline: {str(e).removeprefix('problem: ')}") from e
    return {**d["controller"], "filter": {f: d["estimator"][f] for f in _core.filter_knob_names()}}


def label(name: str, controller: dict[str, Any]) -> str:
    """How a static controller is called in tables: ``X gains`` or ``X mpc``."""
    return f"{name} {controller.get('type', 'gains')}"


def with_controller(p: Any, controller: dict[str, Any]) -> Any:
    """``p`` (its tasks, robots, noise) driven by another ``controller`` section (with its
    ``filter``, the process noise its filter assumes, if it has one: a
    :func:`baseline_controller`)."""
    d = p.to_dict()
    c = dict(controller)
    d["estimator"].update(c.pop("filter", None) or {})
    d["controller"] = c
    return load_problem(d)


def run_static(
    p: Any, controllers: dict[str, dict[str, Any]], seeds: np.ndarray
) -> dict[str, dict[str, np.ndarray]]:
    """Every static controller on ``p``'s tasks of ``seeds``: per name, the metric arrays.
    Controllers whose problems differ only in the values of their law's knobs (the gains of
    geometric ones, the weights of MPC ones otherwise alike) run as knob rows of one
    ``batch_rollout``."""
    problems = {n: with_controller(p, c) for n, c in controllers.items()}
    groups: list[tuple[Any, list[str]]] = []
    for n, q in problems.items():
        values = q.knobs["values"]
        for base, names in groups:
            if base.knobs["names"] == q.knobs["names"] and base.with_knobs(values) == q:
                names.append(n)
                break
        else:
            groups.append((q, [n]))
    out: dict[str, dict[str, np.ndarray]] = {}
    # In calls of at most the core's episodes per rollout (rows x seeds).
    per = max(1, _core.MAX_ROLLOUT_EPISODES // len(seeds))
    for base, names in groups:
        for i in range(0, len(names), per):
            part = names[i : i + per]
            res = batch_rollout(base, [problems[n].knobs["values"] for n in part], seeds)
            out |= {n: {k: v[j] for k, v in res.items()} for j, n in enumerate(part)}
    return {n: out[n] for n in controllers}


def static_controllers(
    env_kwargs: dict[str, Any], baselines: list[str] | str | Path | None = None
) -> tuple[Any, dict[str, dict[str, Any]]]:
    """The problem of a run's ``env_kwargs`` (with its ``randomize`` override) and the
    controller section of each baseline (default: :func:`default_baselines`), checked before
    any work is done."""
    problem_src = env_kwargs.get("problem", "empty")
    p = with_randomize(load_problem(problem_src), env_kwargs.get("randomize"))
    if baselines is None:
        baselines = default_baselines(problem_src)
    elif isinstance(baselines, str | Path):
        baselines = [baselines]
    names = [str(b) for b in baselines]
    for b in names:
        if b in ("policy", "default"):
            raise EvaluationError(f"--baseline: {b!r} is a reserved name (a column of the CSV)")
    return p, {b: baseline_controller(b) for b in names}


Normalize = Callable[[np.ndarray], np.ndarray]


def observation_normalizer(vecnormalize: Path | None) -> Normalize:
    """The observation normalization of a run's ``vecnormalize.pkl`` (identity without)."""
    import pickle

    if vecnormalize is None:
        return lambda o: o
    with open(vecnormalize, "rb") as f:
        vn = pickle.load(f)
    return vn.normalize_obs


@dataclass(frozen=True)
class Policy:
    """A trained model as it acts in the env of its run: deterministic, its observations
    passed through ``normalize``."""

    model: Any
    env_id: str
    env_kwargs: dict[str, Any]
    normalize: Normalize

    def act(self, obs: Any) -> Any:
        action, _ = self.model.predict(self.normalize(obs), deterministic=True)
        return action


def load_policy(path: Path, cfg: dict[str, Any]) -> Policy:
    """The model at ``path`` (a :func:`load_run`'s) as it acts in its run's env: on the CPU,
    deterministic, with the run's observation normalization (``vecnormalize.pkl`` beside it).
    The one loader of :func:`evaluate` and of :class:`diffsim_env.Onboard`."""
    import stable_baselines3 as sb3

    algo = getattr(sb3, str(cfg["algo"]), None)
    if algo is None:
        raise EvaluationError(f"--model: unknown algorithm {cfg['algo']!r} in config.yaml")
    try:
        with warnings.catch_warnings():
            # An SAC model trained with n-step returns saved its replay buffer's class, and
            # loading it warns that n_steps is ignored: no replay buffer is used here.
            warnings.filterwarnings("ignore", message="`n_steps=.* is ignored")
            model = algo.load(path, device="cpu")
    except Exception as e:  # SB3 raises many kinds for a file that is not its model
        raise EvaluationError(f"--model: cannot load {path} as {cfg['algo']}: {e}") from e
    vn_path = path.parent / "vecnormalize.pkl"
    return Policy(
        model,
        cfg["env_id"],
        dict(cfg.get("env_kwargs") or {}),
        observation_normalizer(vn_path if vn_path.is_file() else None),
    )


def policy_env(env_id: str, env_kwargs: dict[str, Any], episodes: int, seed: int) -> Any:
    """The vector env a policy is evaluated in: one sub-environment a task; the vector env's
    size limits are the user's ``--episodes``."""
    from diffsim_env.sb3 import DiffDriveVecEnv

    try:
        return DiffDriveVecEnv(env_id, num_envs=episodes, seed=seed, **env_kwargs)
    except ValueError as e:
        if str(e).startswith("num_envs: "):
            raise EvaluationError(f"--episodes: {str(e).removeprefix('num_envs: ')}") from None
        raise


def run_policy(policy: Policy, episodes: int, seed: int, venv: Any = None) -> dict[str, np.ndarray]:
    """The policy's first episode on each of ``episodes`` sub-environments (seeds seed + i),
    in ``venv`` when given (a :func:`policy_env` of them)."""
    model, env_id = policy.model, policy.env_id
    venv = policy_env(env_id, policy.env_kwargs, episodes, seed) if venv is None else venv
    if venv.observation_space.shape != model.observation_space.shape:
        raise EvaluationError(
            f"--model: the model observes {model.observation_space.shape}, "
            f"{env_id} gives {venv.observation_space.shape}: a model for another env?"
        )
    if venv.action_space.shape != model.action_space.shape:
        raise EvaluationError(
            f"--model: the model acts with {model.action_space.shape}, "
            f"{env_id} takes {venv.action_space.shape}: a model for another env?"
        )
    out = {name: np.full(episodes, np.nan) for name in METRICS}
    done = np.zeros(episodes, dtype=bool)
    obs = venv.reset()
    max_steps = 10_000_000 // episodes + 100_000
    for _ in range(max_steps):
        obs, _, dones, infos = venv.step(policy.act(obs))
        for i in np.flatnonzero(dones & ~done):
            for name in METRICS:
                out[name][i] = float(infos[i][name])
            done[i] = True
        if done.all():
            break
    venv.close()
    if not done.all():
        raise EvaluationError("the policy's episodes did not end")
    out["collided"] = out["collided"] > 0.5
    return out


def replay(policy: Policy, seed: int) -> tuple[dict[str, np.ndarray], Any, dict[str, Any]]:
    """One logged episode of the policy: (log, episode problem, metrics)."""
    from diffsim_env.envs import make_env

    env = make_env(_env_name(policy.env_id), **policy.env_kwargs)
    env._core.enable_log()
    obs, _ = env.reset(seed=seed)
    while True:
        obs, _, term, trunc, info = env.step(policy.act(obs))
        if term or trunc:
            break
    return env._core.log(), env.episode_problem, info


def evaluate(
    model_path: str | Path,
    env_id: str | None = None,
    problem: str | None = None,
    episodes: int = EVAL_EPISODES,
    seed: int = EVAL_SEED0,
    out_dir: str | Path = ".",
    name: str | None = None,
    replay_episode: bool = True,
    say: Callable[[str], None] = lambda _m: None,
    baselines: list[str] | str | Path | None = None,
) -> dict[str, Any]:
    """Evaluate a policy, the problem's gains and ``baselines`` (default:
    :func:`default_baselines`) on the same tasks; see the module doc."""
    import stable_baselines3 as sb3

    if name is not None:
        _check_name(name, "--name")
    # Checked before the model is loaded. The tasks run as one vector env of ``episodes``
    # sub-environments with seeds seed .. seed + episodes - 1.
    if not 1 <= episodes <= _core.MAX_ENVS:
        raise EvaluationError(f"--episodes must be in [1, {_core.MAX_ENVS}], got {episodes}")
    if not 0 <= seed <= 2**64 - episodes:
        raise EvaluationError(f"--seed must be in [0, 2**64 - --episodes ({episodes})], got {seed}")
    path, cfg = load_run(model_path)
    if name is None:  # the run's own name: a path there would write outside the outputs too
        name = _check_name(cfg.get("name") or path.parent.name, f"{path.parent}: name")
    trained_on = _env_name(cfg["env_id"])
    if env_id is not None and _env_name(env_id) != trained_on:
        raise EvaluationError(
            f"--env: the model was trained on {trained_on}, not {_env_name(env_id)}"
        )
    env_kwargs = dict(cfg.get("env_kwargs") or {})
    if problem is not None:
        env_kwargs["problem"] = problem
    if getattr(sb3, str(cfg["algo"]), None) is None:
        raise EvaluationError(f"--model: unknown algorithm {cfg['algo']!r} in config.yaml")
    # The problem, the baselines and the tasks' env first: bad input is an error before the
    # model is loaded and before any work.
    problem_src = env_kwargs.get("problem", "empty")
    p, others = static_controllers(env_kwargs, baselines)
    venv = policy_env(cfg["env_id"], env_kwargs, episodes, seed)
    agent = load_policy(path, {**cfg, "env_kwargs": env_kwargs})

    say(f"policy on {episodes} tasks")
    policy = run_policy(agent, episodes, seed, venv)
    say(f"the problem's controller and {len(others)} baseline(s) on the same tasks")
    seeds = np.arange(seed, seed + episodes, dtype=np.uint64)
    static = run_static(p, {"default": p.to_dict()["controller"], **others}, seeds)
    default = static.pop("default")

    def lost(other: dict[str, np.ndarray]) -> np.ndarray:
        return (policy["collided"] > 0) & ~(other["collided"] > 0)

    result = {
        "model": str(path),
        "algo": cfg["algo"],
        "env_id": trained_on,
        "env_kwargs": env_kwargs,
        "episodes": episodes,
        "seeds": [int(seed), int(seed) + episodes - 1],
        "trained": cfg.get("trained", {}),
        "problem": str(problem_src),
        "policy": summarize(policy),
        "default": {**summarize(default), "controller": p.to_dict()["controller"]},
        "difference": paired(policy["tracking_cost"], default["tracking_cost"], lost(default)),
        "baselines": {
            b: {
                **summarize(m),
                "controller": others[b],
                "difference": paired(policy["tracking_cost"], m["tracking_cost"], lost(m)),
            }
            for b, m in static.items()
        },
    }
    out = Path(out_dir)
    rel = {
        "json": f"results/eval_{name}.json",
        "csv": f"results/eval_{name}.csv",
        "comparison": f"visualize/eval_{name}_comparison.pdf",
    }
    if replay_episode:
        rel["replay_pdf"] = f"visualize/eval_{name}_replay.pdf"
        rel["replay_html"] = f"visualize/eval_{name}_replay.html"
    controllers = {"policy": policy, "default": default, **static}
    # The worst tasks of the strongest static controller (the lowest mean cost) and of the
    # policy, by seed: the episodes to look at first.
    ref_name = min(
        ["default", *static], key=lambda c: float(np.mean(controllers[c]["tracking_cost"]))
    )
    ref = controllers[ref_name]["tracking_cost"]
    result["worst_tasks"] = {
        "of": ref_name,
        "seeds": [int(seeds[i]) for i in worst_tasks(ref)],
        "policy_seeds": [int(seeds[i]) for i in worst_tasks(policy["tracking_cost"])],
    }
    cols = ["seed"] + [f"{c}_{m}" for c in controllers for m in METRICS]
    values = np.column_stack(
        [np.asarray(v[m], dtype=float) for v in controllers.values() for m in METRICS]
    )
    # Every output is staged and moved into place only when all were written.
    with staged_outputs(out, list(rel.values())) as staged:
        paths = {k: staged[v] for k, v in rel.items()}
        with open(paths["csv"], "w") as f:
            # Seeds as exact integers (a float format would print 1.1e+10 for 11,000,000,000).
            f.write(",".join(cols) + "\n")
            for sd, row in zip(seeds.tolist(), values, strict=True):
                f.write(f"{sd}," + ",".join(f"{x:.10g}" for x in row) + "\n")
        _plot(paths["comparison"], policy, controllers[ref_name], ref_name, seeds, result)
        if replay_episode:
            say("replay")
            from diffsim_env.viz.meshcat_html import write_meshcat_html
            from diffsim_env.viz.report import write_simulation_pdf

            log, ep_problem, metrics = replay(agent, seed)
            title = f"{name} on seed {seed}"
            write_simulation_pdf(paths["replay_pdf"], log, ep_problem, metrics, title=title)
            write_meshcat_html(paths["replay_html"], log, ep_problem, title=title, metrics=metrics)
        result["files"] = {k: str(out / v) for k, v in rel.items()}
        paths["json"].write_text(strict_json(result))
    return result


def _plot(
    path: Path,
    policy: dict[str, np.ndarray],
    other: dict[str, np.ndarray],
    other_name: str,
    seeds: np.ndarray,
    res: dict[str, Any],
) -> None:
    """Per task, the policy's cost against ``other``'s (the worst 1% of either marked, the
    worst few labelled with their seeds), and the histogram of the relative differences."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 5))
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(1, 2)
    d, p = other["tracking_cost"], policy["tracking_cost"]
    worst = np.union1d(worst_tasks(d), worst_tasks(p))
    rest = np.setdiff1d(np.arange(len(d)), worst)
    ax1.loglog(d[rest], p[rest], ".", alpha=0.5, markersize=3, label="task")
    ax1.loglog(d[worst], p[worst], "o", color="#c0392b", markersize=4, label="worst 1% of either")
    for i in worst[np.argsort(-np.maximum(d[worst], p[worst]))][:3]:
        ax1.annotate(
            str(int(seeds[i])),
            (d[i], p[i]),
            fontsize=7,
            xytext=(-4, 4),
            textcoords="offset points",
            ha="right",
        )
    lo, hi = float(min(d.min(), p.min())), float(max(d.max(), p.max()))
    ax1.plot([lo, hi], [lo, hi], "k--", linewidth=0.8, label="equal")
    name = Path(res["problem"]).stem if other_name == "default" else other_name
    controller = (res["default"] if other_name == "default" else res["baselines"][name])[
        "controller"
    ]
    ax1.set_xlabel(f"{label(name, controller)} tracking_cost")
    ax1.set_ylabel("policy tracking_cost")
    ax1.set_title("per task (below the line: policy better)", fontsize=10)
    ax1.legend(fontsize=8)
    ax1.grid(True, which="both", alpha=0.3)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(d > 0, (p - d) / d, 0.0)
    ax2.hist(100 * np.clip(rel, -1, 1), bins=50)
    ax2.axvline(0, color="k", linewidth=0.8)
    diff = (
        res["difference"] if other_name == "default" else res["baselines"][other_name]["difference"]
    )
    m = diff["tracking_cost_policy_minus_default"]
    ax2.set_title(
        f"mean diff {m['mean']:.3g} [{m['ci95'][0]:.3g}, {m['ci95'][1]:.3g}]\n"
        f"relative {100 * diff['relative_change']:+.1f}%, median "
        f"{100 * diff['median_relative_change']:+.1f}%, wins "
        f"{100 * diff['policy_better_fraction']:.0f}%",
        fontsize=10,
    )
    ax2.set_xlabel(f"policy vs {label(name, controller)} per task [%] (clipped to +-100)")
    ax2.set_ylabel("tasks")
    fig.suptitle(f"{res['algo']} on {res['env_id']}: {res['episodes']} held-out tasks", fontsize=12)
    fig.tight_layout()
    fig.savefig(path)


def table(res: dict[str, Any]) -> str:
    """The result as a Markdown table: every controller, then the policy against each."""
    rows = [
        "| controller | tracking_cost (mean, 95% CI) | median | worst 1% share of the mean "
        "| rms_pos [m] | rms_heading [rad] | final_error [m] | collisions |",
        "|---|---|---|---|---|---|---|---|",
    ]
    stem = Path(res.get("problem", "problem")).stem
    default_label = f"{label(stem, res['default'].get('controller', {}))} (default)"
    named = [(label(b, s.get("controller", {})), s) for b, s in res.get("baselines", {}).items()]
    controllers = [("policy", res["policy"]), (default_label, res["default"]), *named]
    for name, s in controllers:
        tc = s["tracking_cost"]
        if s.get("mpc_fallbacks"):
            name += (
                f" (MPC fell back to the geometric law on {s['mpc_fallbacks']} ticks of "
                f"{s['mpc_fallback_tasks']} tasks)"
            )
        rows.append(
            f"| {name} | {tc['mean']:.4g} [{tc['ci95'][0]:.4g}, {tc['ci95'][1]:.4g}] | "
            f"{s['median_tracking_cost']:.4g} | {100 * s['worst_1pct_share']:.1f}% | "
            f"{s['rms_pos']:.4f} | {s['rms_heading']:.4f} | {s['final_error']:.4f} | "
            f"{100 * s['collision_rate']:.1f}% |"
        )
    rows.append("")
    against = [(default_label, res["difference"])]
    against += [(n, s["difference"]) for n, s in named]
    for name, d in against:
        m = d["tracking_cost_policy_minus_default"]
        rows.append(
            f"policy - {name}: {m['mean']:+.3g} [{m['ci95'][0]:+.3g}, {m['ci95'][1]:+.3g}] "
            f"({100 * d['relative_change']:+.1f}%, median per task "
            f"{100 * d['median_relative_change']:+.1f}%; policy better on "
            f"{100 * d['policy_better_fraction']:.0f}% of {res['episodes']} tasks; "
            f"{'significant' if d['significant'] else 'not significant'} at 95%)"
        )
    return "\n".join(rows)

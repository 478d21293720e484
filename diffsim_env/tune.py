"""Gain tuning by active learning: Optuna over Monte-Carlo batches of the Rust core.

What is tuned is the problem's controller: the geometric law's seven gains, or, for a problem
whose controller is MPC (``controller.type: mpc``), MPC's four weights (position, heading,
effort, rate), in the same log-scale box around the given values.

Each trial proposes the seven gains in a log-scale search space around the problem's gains
(:func:`bounds`: ``[g/10, 10 g]``, or ``[1e-3, 10]`` for a gain given as 0), evaluates them with
:func:`diffsim_env.batch_rollout` on ``R`` training seeds (the same seeds for every trial:
common random numbers, so the objective is a deterministic function of the gains) and
minimizes the mean ``tracking_cost`` (``cost="legacy"``: ``tracking_cost_legacy``, the pairing
of the established implementation; the sampler sees its logarithm, which has the same
minimizer and a far smoother landscape). The study opens with the problem's own gains (clipped
into the space) as its first trial and a one-at-a-time screening design (each gain times and
divided by 4), so the GP starts from the neighbourhood of a working controller instead of
random corners of a 7-D box; these count towards ``trials`` of the process that creates the
study. Samplers: Optuna's GP-based Bayesian optimization (default), TPE, CMA-ES.
With ``storage`` (an RDB URL: SQLite for one machine, PostgreSQL or MySQL for many), several
processes share one study. The result is checked on held-out seeds that training never saw.

    diffsim tune --problem tune_benchmark --trials 60 --realizations 64 --output results/tune
"""

from __future__ import annotations

import csv
import json
import math
import os
import socket
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from diffsim_env._core import gain_names, mpc_weight_names
from diffsim_env.problem import ProblemLike, load_problem
from diffsim_env.stats import mean_ci
from diffsim_env.vector import batch_rollout

GAIN_NAMES = tuple(gain_names())
MPC_WEIGHT_NAMES = tuple(mpc_weight_names())

#: Search range around each given gain ``g`` (log scale): ``[g / SPAN, g * SPAN]``; a gain given
#: as 0 (a term switched off) searches ``ZERO_RANGE``.
SPAN = 10.0
ZERO_RANGE = (1e-3, 10.0)
#: Factor of the one-at-a-time screening trials that open every study.
SCREEN = 4.0
SAMPLERS = ("gp", "tpe", "cmaes")
#: The costs a study can minimize: the metric of each (see the README's "Tracking cost").
COSTS = {"aligned": "tracking_cost", "legacy": "tracking_cost_legacy"}
#: The command line's default time budget of a study (seconds of trials): with the start-up
#: and the held-out check, ``diffsim tune`` with its defaults ends within 10 s. How many
#: trials fit in it depends on the machine. (:func:`tune` itself has no limit by default.)
DEFAULT_TIMEOUT = 6.0
#: First seed of the held-out evaluation (training seeds start at ``seed * 10**6``).
HELDOUT_SEED0 = 2**40


class TuneError(ValueError):
    """A bad argument (printed as one line by the CLI)."""


def make_sampler(name: str, seed: int | None, n_startup: int) -> Any:
    """The Optuna sampler called ``name``."""
    import warnings

    import optuna

    if name == "gp":
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return optuna.samplers.GPSampler(
                seed=seed, n_startup_trials=n_startup, deterministic_objective=True
            )
    if name == "tpe":
        return optuna.samplers.TPESampler(seed=seed, multivariate=True)
    if name == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    raise TuneError(f"--sampler: expected one of {', '.join(SAMPLERS)}, got {name!r}")


def training_seeds(seed: int, realizations: int) -> np.ndarray:
    """The common random numbers of a study: ``seed * 10**6 + 0 .. R-1``."""
    return np.arange(realizations, dtype=np.uint64) + np.uint64(seed * 10**6)


def knobs(p: Any) -> tuple[tuple[str, ...], list[float], str]:
    """What a study of ``p`` tunes: names, given values and the summary's key: the seven
    gains of the geometric law, or MPC's four weights."""
    if p.controller_type == "mpc":
        return MPC_WEIGHT_NAMES, list(p.mpc_weights), "mpc_weights"
    return GAIN_NAMES, list(p.gains), "gains"


def with_knobs(p: Any, values: list[float]) -> Any:
    """``p`` with these values of its :func:`knobs`."""
    return p.with_mpc_weights(values) if p.controller_type == "mpc" else p.with_gains(values)


def rollout_rows(
    p: Any, rows: list[list[float]], seeds: np.ndarray, threads: int | None = None
) -> dict[str, np.ndarray]:
    """``batch_rollout`` of every row of :func:`knobs` values on ``seeds``: ``(M, R)``."""
    if p.controller_type != "mpc":
        return batch_rollout(p, np.array(rows), seeds, threads=threads)
    outs = [batch_rollout(p.with_mpc_weights(r), None, seeds, threads=threads) for r in rows]
    return {k: np.concatenate([o[k] for o in outs]) for k in outs[0]}


def bounds(
    given: list[float], names: tuple[str, ...] = GAIN_NAMES
) -> dict[str, tuple[float, float]]:
    """The log-scale search range of each value around the given ones."""
    return {
        n: (g / SPAN, g * SPAN) if g > 0 else ZERO_RANGE for n, g in zip(names, given, strict=True)
    }


def initial_design(
    given: list[float], box: dict[str, tuple[float, float]], names: tuple[str, ...] = GAIN_NAMES
) -> list[dict[str, float]]:
    """The given values (clipped into ``box``), then each alone times and divided by
    :data:`SCREEN`."""

    def clip(n: str, v: float) -> float:
        return float(min(max(v, box[n][0]), box[n][1]))

    center = {n: clip(n, g) for n, g in zip(names, given, strict=True)}
    design = [center]
    for n in names:
        for m in (1.0 / SCREEN, SCREEN):
            design.append({**center, n: clip(n, center[n] * m)})
    return design


def heldout(
    problem: Any,
    rows: dict[str, list[float]],
    n: int,
    threads: int | None = None,
    metric: str = "tracking_cost",
) -> dict[str, Any]:
    """Each row of :func:`knobs` values on the same ``n`` held-out seeds: means with 95% CIs
    (of ``metric`` and of the other tracking cost), and the paired difference of ``metric`` of
    the last row against the first."""
    seeds = np.arange(n, dtype=np.uint64) + np.uint64(HELDOUT_SEED0)
    names = list(rows)
    key = knobs(problem)[2]
    out = rollout_rows(problem, [rows[k] for k in names], seeds, threads=threads)
    res: dict[str, Any] = {"seeds": [int(seeds[0]), int(seeds[-1])], "n": n, "metric": metric}
    for i, k in enumerate(names):
        res[k] = {key: rows[k]}
        for c in COSTS.values():
            m, lo, hi = mean_ci(out[c][i])
            res[k][c] = {"mean": m, "ci95": [lo, hi]}
        res[k] |= {
            "rms_pos": float(out["rms_pos"][i].mean()),
            "rms_heading": float(out["rms_heading"][i].mean()),
            "final_error": float(out["final_error"][i].mean()),
            "collision_rate": float(out["collided"][i].mean()),
        }
    dm, dlo, dhi = mean_ci(out[metric][-1] - out[metric][0])
    base = float(out[metric][0].mean())
    res["improvement"] = {
        "relative": -dm / base,
        "difference": {"mean": dm, "ci95": [dlo, dhi]},
    }
    return res


def tune(
    problem: ProblemLike = "tune_benchmark",
    trials: int = 60,
    realizations: int = 64,
    sampler: str = "gp",
    seed: int = 0,
    storage: str | None = None,
    study: str | None = None,
    timeout: float | None = None,
    output: str | os.PathLike | None = "results/tune",
    heldout_seeds: int = 1000,
    progress: bool = True,
    say: Callable[[str], None] = lambda _m: None,
    cost: str = "aligned",
) -> dict[str, Any]:
    """Tune the gains of ``problem``; see the module docstring. Returns the summary.
    ``cost``: ``"aligned"`` (``tracking_cost``) or ``"legacy"`` (``tracking_cost_legacy``,
    the established implementation's pairing); ``timeout=None``: no time limit."""
    import optuna

    if isinstance(trials, bool) or int(trials) < 1:
        raise TuneError(f"--trials must be >= 1, got {trials}")
    if isinstance(realizations, bool) or int(realizations) < 1:
        raise TuneError(f"--realizations must be >= 1, got {realizations}")
    if heldout_seeds < 2:
        raise TuneError(f"--heldout must be >= 2, got {heldout_seeds}")
    if not 0 <= seed < 2**32:
        raise TuneError(f"--seed must be in [0, 2**32), got {seed}")
    if timeout is not None and not timeout > 0:
        raise TuneError(f"--timeout must be > 0 (0 on the command line: no limit), got {timeout}")
    if cost not in COSTS:
        raise TuneError(f"--cost: expected one of {', '.join(COSTS)}, got {cost!r}")
    metric = COSTS[cost]
    if sampler not in SAMPLERS:
        raise TuneError(f"--sampler: expected one of {', '.join(SAMPLERS)}, got {sampler!r}")
    p = load_problem(problem)
    names, given, key = knobs(p)
    box = bounds(given, names)
    design = initial_design(given, box, names)
    smp = make_sampler(sampler, seed, len(design))
    seeds = training_seeds(seed, realizations)
    # The cost is part of the name: a shared study never mixes the two objectives.
    study_name = study or (
        f"diffsim-{Path(str(problem)).stem}-{sampler}-s{seed}-r{realizations}"
        + ("" if cost == "aligned" else f"-{cost}")
    )
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    st, created = _open_study(study_name, storage, smp)
    worker = f"{socket.gethostname()}:{os.getpid()}"
    dists = {n: optuna.distributions.FloatDistribution(*box[n], log=True) for n in names}
    t_start = time.perf_counter()

    def cost_of(g: list[float]) -> float:
        return float(rollout_rows(p, [g], seeds)[metric].mean())

    def attrs(c: float) -> dict[str, Any]:
        return {"worker": worker, "wall": time.perf_counter() - t_start, metric: c}

    say(f"{trials} trials of {realizations} realizations, sampler {sampler}, study {study_name}")
    remaining = int(trials)
    if created:
        # The process that creates the study runs its opening design (the given gains first)
        # and records the trials directly: no waiting queue for concurrent workers to race on.
        for i, params in enumerate(design[:remaining]):
            c = cost_of([params[n] for n in names])
            st.add_trial(
                optuna.trial.create_trial(
                    params=params,
                    distributions=dists,
                    value=math.log(c),
                    user_attrs={**attrs(c), "design": i, "given": i == 0},
                )
            )
        remaining -= min(len(design), remaining)

    def objective(trial: Any) -> float:
        g = [trial.suggest_float(n, *box[n], log=True) for n in names]
        c = cost_of(g)
        for k, v in attrs(c).items():
            trial.set_user_attr(k, v)
        return math.log(c)

    if remaining > 0:
        st.optimize(
            objective,
            n_trials=remaining,
            timeout=timeout,
            show_progress_bar=progress and sys.stderr.isatty(),
        )
    wall = time.perf_counter() - t_start
    best = [float(st.best_params[n]) for n in names]

    say(f"held-out evaluation on {heldout_seeds} seeds")
    t1 = time.perf_counter()
    ho = heldout(p, {"given": given, "tuned": best}, heldout_seeds, metric=metric)
    ho_wall = time.perf_counter() - t1
    summary = {
        "problem": str(problem),
        "study": study_name,
        "storage": storage,
        "sampler": sampler,
        "cost": cost,
        "metric": metric,
        "timeout": timeout,
        "seed": seed,
        "trials_this_run": int(trials),
        "trials_in_study": len(st.trials),
        "realizations": realizations,
        "training_seeds": [int(seeds[0]), int(seeds[-1])],
        "controller": p.controller_type,
        "tuned": list(names),
        "search_space": {n: {"low": box[n][0], "high": box[n][1], "log": True} for n in names},
        f"given_{key}": given,
        f"tuned_{key}": best,
        "training_cost": {
            "given": cost_of(given),
            "given_clipped_into_the_space": _given_value(st),
            "tuned": math.exp(st.best_value),
        },
        "heldout": ho,
        "wall_seconds": {"tuning": wall, "heldout": ho_wall},
    }
    if output is not None:
        _write_outputs(Path(output), p, st, summary)
    return summary


def _open_study(name: str, storage: str | None, sampler: Any) -> tuple[Any, bool]:
    """Create the study, or load it if another process made it; ``(study, created)``.

    Processes that start together race to create the storage's tables; the loser retries.
    """
    import optuna

    last: Exception | None = None
    for attempt in range(6):
        try:
            try:
                st = optuna.create_study(
                    study_name=name, storage=storage, sampler=sampler, direction="minimize"
                )
                return st, True
            except optuna.exceptions.DuplicatedStudyError:
                return optuna.load_study(study_name=name, storage=storage, sampler=sampler), False
        except Exception as e:  # SQLAlchemy raises many kinds for a bad or unreachable URL
            last = e
            # Racing creators: a unique-key clash, a locked file, or a table the other
            # process created between our check and our CREATE TABLE.
            racing = "IntegrityError" in type(e).__name__ or any(
                m in str(e) for m in ("locked", "already exists")
            )
            if not racing:
                break
            time.sleep(0.2 * (attempt + 1))
    raise TuneError(f"--storage: cannot open {storage!r}: {type(last).__name__}: {last}") from last


def _given_value(st: Any) -> float | None:
    for t in st.trials:
        if t.user_attrs.get("given") and t.value is not None:
            return math.exp(t.value)
    return None


def _write_outputs(out_dir: Path, p: Any, st: Any, summary: dict[str, Any]) -> None:
    """The four outputs, all or nothing (staged, then moved into ``out_dir``)."""
    from diffsim_env._staging import staged_outputs

    names = ["tuned.yaml", "trials.csv", "convergence.pdf", "summary.json"]
    with staged_outputs(out_dir, names) as paths:
        _write_staged(paths, p, st, summary)


def _write_staged(paths: dict[str, Path], p: Any, st: Any, summary: dict[str, Any]) -> None:
    names, _, key = knobs(p)
    paths["tuned.yaml"].write_text(
        f"# The problem with the {key.replace('_', ' ')} found by `diffsim tune` "
        f"(study {summary['study']}, {summary['trials_in_study']} trials).\n"
        + with_knobs(p, summary[f"tuned_{key}"]).to_yaml()
    )
    trials = [t for t in st.trials if t.value is not None]
    with open(paths["trials.csv"], "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["number", summary["metric"], *names, "worker", "wall_seconds", "design"])
        for t in trials:
            w.writerow(
                [
                    t.number,
                    math.exp(t.value),
                    *[t.params.get(n) for n in names],
                    t.user_attrs.get("worker", ""),
                    t.user_attrs.get("wall", ""),
                    t.user_attrs.get("design", ""),
                ]
            )
    _plot_convergence(paths["convergence.pdf"], trials, summary["metric"])
    paths["summary.json"].write_text(json.dumps(summary, indent=2))


def _plot_convergence(path: Path, trials: list[Any], metric: str) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2))
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(1, 2)
    vals = np.exp(np.array([t.value for t in trials]))
    best = np.minimum.accumulate(vals) if len(vals) else vals
    ax1.semilogy(np.arange(len(vals)), vals, ".", alpha=0.4, label="trial")
    ax1.semilogy(np.arange(len(vals)), best, "-", label="best so far")
    ax1.set_xlabel("trial")
    ax1.set_ylabel(f"mean {metric} (training seeds)")
    ax1.legend()
    ax1.grid(True, which="both", alpha=0.3)
    wall = np.array([float(t.user_attrs.get("wall", np.nan)) for t in trials])
    order = np.argsort(wall)
    ax2.semilogy(wall[order], np.minimum.accumulate(vals[order]), "-")
    ax2.set_xlabel("wall time [s] (of the process that ran each trial)")
    ax2.set_ylabel(f"best mean {metric}")
    ax2.grid(True, which="both", alpha=0.3)
    fig.suptitle("gain tuning: convergence")
    fig.tight_layout()
    fig.savefig(path)


def table(summary: dict[str, Any]) -> str:
    """The held-out comparison as a Markdown table."""
    ho = summary["heldout"]
    metric = summary.get("metric", "tracking_cost")
    key = "mpc_weights" if summary.get("controller") == "mpc" else "gains"
    names = ", ".join(summary.get("tuned", GAIN_NAMES))
    rows = [
        f"held-out: {ho['n']} fresh seeds; training: {summary['realizations']} seeds, "
        f"{summary['trials_in_study']} trials ({summary['sampler']}) in "
        f"{summary['wall_seconds']['tuning']:.1f} s",
        "",
        f"| {key} | {names} | {metric} (mean, 95% CI) | rms_pos [m] | rms_heading [rad] |",
        "|---|---|---|---|---|",
    ]
    for k in ("given", "tuned"):
        r = ho[k]
        tc = r[metric]
        g = ", ".join(f"{v:.3g}" for v in r[key])
        rows.append(
            f"| {k} | {g} | {tc['mean']:.6f} [{tc['ci95'][0]:.6f}, {tc['ci95'][1]:.6f}] | "
            f"{r['rms_pos']:.5f} | {r['rms_heading']:.5f} |"
        )
    imp = ho["improvement"]
    d = imp["difference"]
    rows.append("")
    rows.append(
        f"tuned vs given on held-out seeds: {100 * imp['relative']:.1f}% lower mean {metric} "
        f"(paired difference {d['mean']:.6f}, 95% CI [{d['ci95'][0]:.6f}, {d['ci95'][1]:.6f}])"
    )
    return "\n".join(rows)

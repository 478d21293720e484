"""Gain tuning: gradient descent over the core's exact derivatives, or Optuna, over
Monte-Carlo batches of the Rust core on common random numbers.

What is tuned is the problem's controller: the geometric law's seven gains, or, for a problem
whose controller is MPC (``controller.type: mpc``), MPC's four weights (position, heading,
effort, rate), in the same log-scale box around the given values.

Every method minimizes the mean ``tracking_cost`` (``cost="legacy"``: ``tracking_cost_legacy``,
the pairing of the established implementation) over ``R`` training seeds, the same seeds for
every evaluation (common random numbers: the objective is a deterministic function of the
gains), in a log-scale box around the problem's gains (:func:`bounds`: ``[g/10, 10 g]``, or
``[1e-3, 10]`` for a gain given as 0). The methods see the logarithm of the mean cost, which
has the same minimizer and a far smoother landscape. Every study opens with the given gains
(clipped into the box) and a one-at-a-time screening design (each gain times and divided by
4), evaluated with :func:`diffsim_env.batch_rollout`; these count towards ``trials``.

Samplers (``sampler=``, ``--sampler``):

- ``gradient`` (the default): projected L-BFGS-B (``method="adam"``: Adam) in log-gain space on the exact
  gradient of the log mean cost, from :func:`diffsim_env.sensitivities` (forward-mode duals of
  the same simulation over all ``R`` seeds in one pass; its values are the plain runs' bit for
  bit). Descents start from the design points, best first, one after another; a descent ends
  when L-BFGS-B converges or its best log-cost has not dropped by :data:`STALL_TOL` in
  :data:`STALL_EVALS` evaluations. **One trial is one evaluation over the R seeds**: a design
  row (a plain batch), or one value-and-gradient evaluation of a descent (about 3-5 plain
  batches of one row). The search ends at ``trials``, at ``timeout``, or when a descent from
  every distinct design point has ended. Collisions and active clips pass zero derivative (the
  cost stays exact; only its descent direction ignores them). It does not use Optuna storage
  (``storage`` with it is a :class:`TuneError`), and it refuses an MPC problem (the
  derivatives differentiate the geometric law only) with a :class:`TuneError` naming the
  problem's controller.
- ``gp`` (Optuna's GP-based Bayesian optimization), ``tpe``, ``cmaes``: Optuna samplers over
  the same box; with ``storage`` (an RDB URL: SQLite for one machine, PostgreSQL or MySQL for
  many) several processes share one study, and the process that creates it runs the opening
  design. Without ``sampler``, an MPC problem or a shared study (``storage``) gets ``gp``.

Why ``gradient`` is the default: ``scripts/bench_tune.py`` ran every sampler with the same
time budget (2 s and 6 s, no trial limit) on the same 64 realizations, runs alternated, 3
study seeds, on ``tune_benchmark``, ``random_tracks`` and ``obstacles`` (a problem no tuner
was run on while they were developed), both costs, and scored each on the same 1000 held-out
seeds (2-core Xeon, shared with other work). The gradient sampler (L-BFGS-B) had the best
median held-out improvement of the four samplers in 10 of the 12 blocks (CMA-ES led
tune_benchmark/aligned/6 s by 0.02 points, TPE random_tracks/legacy/2 s by 3 points); GP, the
previous default, was last in 11 (for example tune_benchmark, legacy cost, 6 s: gradient
-10.7%, CMA-ES -10.7%, TPE -10.0%, GP -5.9%), its trials being the slowest. Against TPE and
CMA-ES the margins are mostly a few tenths of a point.

The result is checked on held-out seeds that training never saw. :func:`fit` is the tuning
alone (no outputs, no held-out check), for callers that retune often, such as an
active-learning loop; :func:`tune` is ``diffsim tune``.

    diffsim tune --problem tune_benchmark --trials 60 --realizations 64 --output results/tune
"""

from __future__ import annotations

import contextlib
import csv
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
from diffsim_env.logs import strict_json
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
#: Optuna's samplers (study-based; ``storage`` shares a study between processes).
OPTUNA_SAMPLERS = ("gp", "tpe", "cmaes")
#: Every sampler: descent on the exact gradient, then Optuna's.
SAMPLERS = ("gradient", *OPTUNA_SAMPLERS)
#: The sampler of ``sampler=None`` (``diffsim tune`` without ``--sampler``) for the geometric
#: law, chosen by measurement (see the module docstring); where the gradient sampler cannot
#: run, an MPC problem (no derivatives) or a shared study (``storage``), the default is
#: :data:`STUDY_SAMPLER`.
DEFAULT_SAMPLER = "gradient"
STUDY_SAMPLER = "gp"
#: Descent methods of the gradient sampler (in log-gain space, projected onto the box);
#: L-BFGS-B had the better median in 8 of the 12 blocks of the benchmark against Adam.
GRADIENT_METHODS = ("lbfgs", "adam")
DEFAULT_METHOD = "lbfgs"
#: Adam's step in log-gain space (0.1: about 10% of each gain per step).
ADAM_LR = 0.1
#: A descent stops when its best log-cost has not dropped by ``STALL_TOL`` in ``STALL_EVALS``
#: evaluations (then the next design point starts one).
STALL_EVALS = 8
STALL_TOL = 1e-3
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
    raise TuneError(f"--sampler: expected one of {', '.join(OPTUNA_SAMPLERS)}, got {name!r}")


def training_seeds(seed: int, realizations: int) -> np.ndarray:
    """The common random numbers of a study: ``seed * 10**6 + 0 .. R-1``."""
    return np.arange(realizations, dtype=np.uint64) + np.uint64(seed * 10**6)


def knobs(p: Any, filter: bool = False) -> tuple[tuple[str, ...], list[float], str]:
    """What a study of ``p`` tunes, as the core states it (``Problem.tuning_knobs``): names,
    given values and the summary's key (the seven gains of the geometric law, or MPC's
    weights; with ``filter``, the filter's process noise after them, and the key ends in
    ``_filter``)."""
    k = p.tuning_knobs(filter)
    return tuple(k["names"]), list(k["values"]), k["key"] + ("_filter" if filter else "")


def with_knobs(p: Any, values: list[float], filter: bool = False) -> Any:
    """``p`` with these values of its :func:`knobs`."""
    return p.with_knobs(values, knobs(p, filter)[2], filter=filter)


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
    filter: bool = False,
) -> dict[str, Any]:
    """Each row of :func:`knobs` values on the same ``n`` held-out seeds: means with 95% CIs
    (of ``metric`` and of the other tracking cost), and the paired difference of ``metric`` of
    the last row against the first."""
    seeds = np.arange(n, dtype=np.uint64) + np.uint64(HELDOUT_SEED0)
    names = list(rows)
    key = knobs(problem, filter)[2]
    out = batch_rollout(problem, [rows[k] for k in names], seeds, threads=threads, filter=filter)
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


def fit(
    problem: ProblemLike,
    seeds: Any,
    cost: str = "aligned",
    sampler: str | None = None,
    trials: int = 100,
    timeout: float | None = None,
    start: list[float] | None = None,
    seed: int = 0,
    method: str = DEFAULT_METHOD,
    storage: str | None = None,
    study: str | None = None,
    progress: bool = False,
    filter: bool = False,
) -> dict[str, Any]:
    """Tune the knobs of ``problem`` (its gains, or an MPC problem's weights) on ``seeds``;
    the best values found. No outputs, no held-out check: the tuning of :func:`tune` alone.

    Args:
        problem: a bundled name, a YAML path, a dict or a ``Problem``.
        seeds: the training seeds (1-D, non-negative integers), the same for every trial.
        cost: ``"aligned"`` (``tracking_cost``) or ``"legacy"`` (``tracking_cost_legacy``).
        sampler: ``"gradient"``, ``"gp"``, ``"tpe"`` or ``"cmaes"`` (see the module
            docstring); ``None``: :data:`DEFAULT_SAMPLER`, or :data:`STUDY_SAMPLER` for an MPC
            problem or with ``storage``.
        trials: most evaluations over ``seeds`` (the opening design included; for
            ``gradient`` one value-and-gradient evaluation is one trial).
        timeout: stop starting trials this many seconds after the start (design included);
            ``None``: no limit.
        start: values to start from instead of the problem's (for example the previous
            round's best); clipped into the box, which stays around the problem's own values.
            The opening design is centred on them.
        seed: seed of the Optuna sampler (the gradient sampler is deterministic).
        method: the gradient sampler's descent, ``"lbfgs"`` or ``"adam"``.
        storage: an Optuna RDB URL (Optuna samplers only).
        study: the study's name in ``storage``.
        progress: Optuna's progress bar (on a terminal).
        filter: tune the filter's process noise too (``estimator.proc_pos_std``,
            ``estimator.proc_theta_std``, after the law's knobs): with an Optuna sampler
            only (the gradient sampler differentiates the gains).

    Returns:
        ``values`` (the best, in the order of ``names``), ``cost`` (their mean cost on
        ``seeds``), ``evaluations`` (trials this call ran), ``wall`` (seconds), ``names``,
        ``key`` (``"gains"`` or ``"mpc_weights"``), ``sampler`` (the one used), ``metric``,
        ``box`` (name: (low, high)), ``trials`` (every trial of the study, oldest first:
        ``number``, ``cost``, ``values``, ``worker``, ``wall``, ``design``: index in the
        opening design or ``None``), ``trials_in_study``, ``start_cost`` (the mean cost of
        the design's first point, the start clipped into the box; ``None`` if the study
        did not record it) and, for ``gradient``, ``descents`` (one per start: design index,
        evaluations, best cost).
    """
    _check_counts(trials=trials, timeout=timeout, seed=seed)
    if cost not in COSTS:
        raise TuneError(f"--cost: expected one of {', '.join(COSTS)}, got {cost!r}")
    metric = COSTS[cost]
    p = load_problem(problem)
    names, given, key = _knobs_checked(p, filter)
    sampler = _resolve_sampler(sampler, p, storage, filter)
    if sampler == "gradient" and storage is not None:
        raise TuneError(
            "--storage: the gradient sampler does not use Optuna storage (its descents are "
            "not shared between processes); use --sampler gp, tpe or cmaes to share a study"
        )
    if method not in GRADIENT_METHODS:
        raise TuneError(f"method: expected one of {', '.join(GRADIENT_METHODS)}, got {method!r}")
    seeds = _check_seeds(seeds)
    box = bounds(given, names)
    if start is not None:
        start = _check_start(start, names)
    design = initial_design(given if start is None else start, box, names)
    run = _gradient if sampler == "gradient" else _optuna
    t0 = time.perf_counter()
    res = run(
        p=p,
        seeds=seeds,
        metric=metric,
        sampler=sampler,
        names=names,
        box=box,
        design=design,
        trials=int(trials),
        deadline=None if timeout is None else t0 + float(timeout),
        t0=t0,
        seed=seed,
        method=method,
        storage=storage,
        study=study,
        progress=progress,
        filter=filter,
    )
    firsts = [t["cost"] for t in res["trials"] if t["design"] == 0]
    return {
        **res,
        "wall": time.perf_counter() - t0,
        "names": list(names),
        "key": key,
        "sampler": sampler,
        "metric": metric,
        "box": box,
        "start_cost": firsts[0] if firsts else None,
    }


#: Most training realizations, held-out seeds and trials of one study (each a batch of whole
#: episodes: beyond these a call would run for hours or fill the memory).
MAX_REALIZATIONS = 100_000
MAX_HELDOUT = 100_000
MAX_STUDY_TRIALS = 100_000


def _check_count(flag: str, v: Any, lo: int, hi: int) -> None:
    """An integer (numpy's too) in ``[lo, hi]``, named by its flag."""
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or not lo <= v <= hi:
        raise TuneError(f"{flag} must be an integer in [{lo}, {hi}], got {v!r}")


def _check_counts(**kw: Any) -> None:
    trials, timeout, seed = kw["trials"], kw["timeout"], kw["seed"]
    if isinstance(trials, bool) or not isinstance(trials, int | np.integer) or trials < 1:
        raise TuneError(f"--trials must be >= 1, got {trials}")
    _check_count("--trials", trials, 1, MAX_STUDY_TRIALS)
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or not 0 <= seed < 2**32:
        raise TuneError(f"--seed must be in [0, 2**32), got {seed}")
    if timeout is not None and not (
        isinstance(timeout, int | float) and math.isfinite(timeout) and timeout > 0
    ):
        raise TuneError(
            f"--timeout must be finite and > 0 (0 on the command line: no limit), got {timeout}"
        )


def _check_seeds(seeds: Any) -> np.ndarray:
    s = np.asarray(seeds)
    if s.ndim != 1 or s.size == 0 or s.dtype.kind not in "iu" or (s < 0).any():
        raise TuneError(
            f"seeds: expected a non-empty 1-D array of non-negative integers, got "
            f"{s.dtype} {s.shape}"
        )
    return s.astype(np.uint64)


def _check_start(start: Any, names: tuple[str, ...]) -> list[float]:
    try:
        v = np.asarray(start, dtype=float)
    except (TypeError, ValueError):
        raise TuneError(f"start: expected {len(names)} numbers, got {start!r}") from None
    if v.shape != (len(names),) or not np.isfinite(v).all() or (v < 0).any():
        raise TuneError(
            f"start: expected {len(names)} finite values >= 0 ({', '.join(names)}), got {start!r}"
        )
    return [float(x) for x in v]


def _knobs_checked(p: Any, filter: bool) -> tuple[tuple[str, ...], list[float], str]:
    """:func:`knobs`, a :class:`TuneError` naming ``--filter`` for a problem without a
    filter."""
    try:
        return knobs(p, filter)
    except ValueError as e:
        raise TuneError(f"--{e}") from None


def _resolve_sampler(sampler: str | None, p: Any, storage: str | None, filter: bool = False) -> str:
    if sampler is None:
        black_box = not p.differentiable or storage is not None or filter
        return STUDY_SAMPLER if black_box else DEFAULT_SAMPLER
    if sampler not in SAMPLERS:
        raise TuneError(f"--sampler: expected one of {', '.join(SAMPLERS)}, got {sampler!r}")
    if sampler == "gradient" and filter:
        raise TuneError(
            "--sampler gradient: it differentiates the gains only, not the filter's process "
            "noise (--filter); use gp, tpe or cmaes, or leave --sampler out (the default is "
            f"{STUDY_SAMPLER} with --filter)"
        )
    if sampler == "gradient" and not p.differentiable:
        raise TuneError(
            f"--sampler gradient: the problem's controller (controller.type: "
            f"{p.controller_type}) has no derivatives (sensitivities differentiate the geometric "
            "law only); use gp, tpe or cmaes, or leave --sampler out (the default is "
            f"{STUDY_SAMPLER} for a law without derivatives)"
        )
    return sampler


class _BudgetSpentError(Exception):
    """The trial budget or the time is spent (ends the gradient sampler's search)."""


class _StalledError(Exception):
    """A descent has stopped improving (ends the descent; the next start follows)."""


def _gradient(**a: Any) -> dict[str, Any]:
    """The gradient sampler (see the module docstring)."""
    from diffsim_env.sensitivity import sensitivities

    p, seeds, metric, names, box = a["p"], a["seeds"], a["metric"], a["names"], a["box"]
    trials, deadline, t0 = a["trials"], a["deadline"], a["t0"]
    worker = f"{socket.gethostname()}:{os.getpid()}"
    lo = np.array([box[n][0] for n in names])
    hi = np.array([box[n][1] for n in names])
    records: list[dict[str, Any]] = []

    def record(values: np.ndarray, c: float, design: int | None) -> None:
        records.append(
            {
                "number": len(records),
                "cost": c,
                "values": [float(v) for v in values],
                "worker": worker,
                "wall": time.perf_counter() - t0,
                "design": design,
            }
        )

    # The opening design: one plain batch of its rows (as many as the budget allows).
    rows = [[d[n] for n in names] for d in a["design"][:trials]]
    costs = batch_rollout(p, rows, seeds)[metric].mean(axis=1)
    for i, (r, c) in enumerate(zip(rows, costs, strict=True)):
        record(np.array(r), float(c), i)

    def value_and_grad(x: np.ndarray) -> tuple[float, np.ndarray]:
        """``log mean cost`` at ``g = exp(x)`` (in the box) and its gradient in ``x``."""
        if len(records) >= trials or (deadline is not None and time.perf_counter() >= deadline):
            raise _BudgetSpentError
        g = np.clip(np.exp(x), lo, hi)
        out = sensitivities(p, list(names), seeds, gains=g)
        m = out["metric_names"].index(metric)
        c = float(out["metrics"][:, m].mean())
        dc = out["metrics_jac"][:, m, :].mean(axis=0)
        record(g, c, None)
        return math.log(c), dc * g / c

    # Starts: the design points, best first (each distinct point once).
    order: list[int] = []
    for i in np.argsort(costs, kind="stable"):
        if all(rows[i] != rows[j] for j in order):
            order.append(int(i))
    descents: list[dict[str, Any]] = []
    descend = _lbfgs if a["method"] == "lbfgs" else _adam
    try:
        for i in order:
            d = {"design": i, "evaluations": 0, "best_cost": float(costs[i])}
            descents.append(d)
            n0 = len(records)
            try:
                descend(value_and_grad, np.log(np.array(rows[i])), np.log(lo), np.log(hi))
            finally:
                mine = records[n0:]
                d["evaluations"] = len(mine)
                d["best_cost"] = min([d["best_cost"], *(t["cost"] for t in mine)])
    except _BudgetSpentError:
        pass
    best = min(records, key=lambda t: t["cost"])
    return {
        "values": best["values"],
        "cost": best["cost"],
        "evaluations": len(records),
        "trials": records,
        "trials_in_study": len(records),
        "study": None,
        "descents": [d for d in descents if d["evaluations"] > 0],
        "method": a["method"],
    }


class _Stalled:
    """Raises :class:`_StalledError` once the best of a descent has not improved by
    :data:`STALL_TOL` in :data:`STALL_EVALS` evaluations."""

    def __init__(self) -> None:
        self.best = math.inf
        self.since = 0

    def __call__(self, f: float) -> None:
        if f < self.best - STALL_TOL:
            self.best, self.since = f, 0
            return
        self.best = min(self.best, f)
        self.since += 1
        if self.since >= STALL_EVALS:
            raise _StalledError


def _lbfgs(vg: Callable, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """Projected L-BFGS-B from ``x0`` (SciPy's, with the box as its bounds)."""
    from scipy.optimize import minimize

    stalled = _Stalled()

    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        f, grad = vg(x)
        stalled(f)
        return f, grad

    with contextlib.suppress(_StalledError):
        minimize(fun, x0, jac=True, method="L-BFGS-B", bounds=list(zip(lo, hi, strict=True)))


def _adam(vg: Callable, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """Adam (step :data:`ADAM_LR`) from ``x0``, each step projected onto the box."""
    b1, b2 = 0.9, 0.999
    x, m, v = x0.copy(), np.zeros_like(x0), np.zeros_like(x0)
    stalled = _Stalled()
    for t in range(1, 10_000):
        f, grad = vg(x)
        try:
            stalled(f)
        except _StalledError:
            return
        m = b1 * m + (1 - b1) * grad
        v = b2 * v + (1 - b2) * grad * grad
        step = ADAM_LR * (m / (1 - b1**t)) / (np.sqrt(v / (1 - b2**t)) + 1e-12)
        x = np.clip(x - step, lo, hi)


def _optuna(**a: Any) -> dict[str, Any]:
    """An Optuna study (see the module docstring)."""
    import optuna

    p, seeds, metric, names, box = a["p"], a["seeds"], a["metric"], a["names"], a["box"]
    design, trials, deadline, t0 = a["design"], a["trials"], a["deadline"], a["t0"]
    smp = make_sampler(a["sampler"], a["seed"], len(design))
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    st, created = _open_study(a["study"] or "diffsim-fit", a["storage"], smp)
    worker = f"{socket.gethostname()}:{os.getpid()}"
    dists = {n: optuna.distributions.FloatDistribution(*box[n], log=True) for n in names}
    n_before = len(st.trials)

    def cost_of(g: list[float]) -> float:
        return float(batch_rollout(p, [g], seeds, filter=a["filter"])[metric].mean())

    def attrs(c: float) -> dict[str, Any]:
        return {"worker": worker, "wall": time.perf_counter() - t0, metric: c}

    remaining = trials
    if created:
        # The process that creates the study runs its opening design (the given gains first)
        # and records the trials directly: no waiting queue for concurrent workers to race on.
        rows = design[:remaining]
        costs = batch_rollout(p, [[r[n] for n in names] for r in rows], seeds, filter=a["filter"])[
            metric
        ]
        for i, (params, c) in enumerate(zip(rows, costs.mean(axis=1), strict=True)):
            st.add_trial(
                optuna.trial.create_trial(
                    params=params,
                    distributions=dists,
                    value=math.log(c),
                    user_attrs={**attrs(float(c)), "design": i, "given": i == 0},
                )
            )
        remaining -= len(rows)

    def objective(trial: Any) -> float:
        g = [trial.suggest_float(n, *box[n], log=True) for n in names]
        c = cost_of(g)
        for k, v in attrs(c).items():
            trial.set_user_attr(k, v)
        return math.log(c)

    left = None if deadline is None else deadline - time.perf_counter()
    if remaining > 0 and (left is None or left > 0):
        st.optimize(
            objective,
            n_trials=remaining,
            timeout=left,
            show_progress_bar=a["progress"] and sys.stderr.isatty(),
        )
    records = [
        {
            "number": t.number,
            "cost": math.exp(t.value),
            "values": [t.params.get(n) for n in names],
            "worker": t.user_attrs.get("worker", ""),
            "wall": t.user_attrs.get("wall", ""),
            "design": t.user_attrs.get("design"),
        }
        for t in st.trials
        if t.value is not None
    ]
    return {
        "values": [float(st.best_params[n]) for n in names],
        "cost": math.exp(st.best_value),
        "evaluations": len(st.trials) - n_before,
        "trials": records,
        "trials_in_study": len(st.trials),
        "study": st.study_name,
    }


def tune(
    problem: ProblemLike = "tune_benchmark",
    trials: int = 60,
    realizations: int = 64,
    sampler: str | None = None,
    seed: int = 0,
    storage: str | None = None,
    study: str | None = None,
    timeout: float | None = None,
    output: str | os.PathLike | None = "results/tune",
    heldout_seeds: int = 1000,
    progress: bool = True,
    say: Callable[[str], None] = lambda _m: None,
    cost: str = "aligned",
    filter: bool = False,
) -> dict[str, Any]:
    """Tune the gains of ``problem`` with :func:`fit` on :func:`training_seeds` (see the
    module docstring), check them on held-out seeds, write the outputs. Returns the summary.
    ``filter``: the filter's process noise is tuned too (see :func:`fit`).
    ``sampler=None``: :data:`DEFAULT_SAMPLER` (:data:`STUDY_SAMPLER` for an MPC problem or
    with ``storage``);
    ``cost``: ``"aligned"`` (``tracking_cost``) or ``"legacy"`` (``tracking_cost_legacy``,
    the established implementation's pairing); ``timeout=None``: no time limit."""
    _check_counts(trials=trials, timeout=timeout, seed=seed)
    if isinstance(realizations, bool) or int(realizations) < 1:
        raise TuneError(f"--realizations must be >= 1, got {realizations}")
    _check_count("--realizations", realizations, 1, MAX_REALIZATIONS)
    if heldout_seeds < 2:
        raise TuneError(f"--heldout must be >= 2, got {heldout_seeds}")
    _check_count("--heldout", heldout_seeds, 2, MAX_HELDOUT)
    if cost not in COSTS:
        raise TuneError(f"--cost: expected one of {', '.join(COSTS)}, got {cost!r}")
    p = load_problem(problem)
    names, given, key = _knobs_checked(p, filter)
    sampler = _resolve_sampler(sampler, p, storage, filter)
    seeds = training_seeds(seed, realizations)
    # The cost and the knobs are part of the name: a shared study never mixes objectives.
    study_name = study or (
        f"diffsim-{Path(str(problem)).stem}-{sampler}-s{seed}-r{realizations}"
        + ("" if cost == "aligned" else f"-{cost}")
        + ("-filter" if filter else "")
    )
    say(f"{trials} trials of {realizations} realizations, sampler {sampler}, study {study_name}")
    res = fit(
        p,
        seeds,
        cost=cost,
        sampler=sampler,
        trials=trials,
        timeout=timeout,
        seed=seed,
        storage=storage,
        study=study_name,
        progress=progress,
        filter=filter,
    )
    metric, box, best = res["metric"], res["box"], res["values"]

    say(f"held-out evaluation on {heldout_seeds} seeds")
    t1 = time.perf_counter()
    ho = heldout(p, {"given": given, "tuned": best}, heldout_seeds, metric=metric, filter=filter)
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
        "trials_this_run": res["evaluations"],
        "trials_in_study": res["trials_in_study"],
        "realizations": realizations,
        "training_seeds": [int(seeds[0]), int(seeds[-1])],
        "controller": p.controller_type,
        "tuned": list(names),
        "key": key,
        "filter": filter,
        "search_space": {n: {"low": box[n][0], "high": box[n][1], "log": True} for n in names},
        f"given_{key}": given,
        f"tuned_{key}": best,
        "training_cost": {
            "given": float(batch_rollout(p, [given], seeds, filter=filter)[metric].mean()),
            "given_clipped_into_the_space": res["start_cost"],
            "tuned": res["cost"],
        },
        "heldout": ho,
        "wall_seconds": {"tuning": res["wall"], "heldout": ho_wall},
    }
    if sampler == "gradient":
        summary["gradient"] = {"method": res["method"], "descents": res["descents"]}
    if output is not None:
        _write_outputs(Path(output), p, res["trials"], summary)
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


def _write_outputs(
    out_dir: Path, p: Any, trials: list[dict[str, Any]], summary: dict[str, Any]
) -> None:
    """The four outputs, all or nothing (staged, then moved into ``out_dir``)."""
    from diffsim_env._staging import staged_outputs

    names = ["tuned.yaml", "trials.csv", "convergence.pdf", "summary.json"]
    with staged_outputs(out_dir, names) as paths:
        _write_staged(paths, p, trials, summary)


def _write_staged(
    paths: dict[str, Path], p: Any, trials: list[dict[str, Any]], summary: dict[str, Any]
) -> None:
    filter = summary["filter"]
    names, _, key = knobs(p, filter)
    what = key.removesuffix("_filter").replace("_", " ") + (
        " and filter process noise" if filter else ""
    )
    paths["tuned.yaml"].write_text(
        f"# The problem with the {what} found by `diffsim tune` "
        f"({summary['sampler']}, study {summary['study']}, {summary['trials_in_study']} "
        "trials).\n" + with_knobs(p, summary[f"tuned_{key}"], filter).to_yaml()
    )
    with open(paths["trials.csv"], "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["number", summary["metric"], *names, "worker", "wall_seconds", "design"])
        for t in trials:
            design = "" if t["design"] is None else t["design"]
            w.writerow([t["number"], t["cost"], *t["values"], t["worker"], t["wall"], design])
    _plot_convergence(paths["convergence.pdf"], trials, summary["metric"])
    paths["summary.json"].write_text(strict_json(summary))


def _plot_convergence(path: Path, trials: list[dict[str, Any]], metric: str) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 4.2))
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(1, 2)
    vals = np.array([t["cost"] for t in trials])
    best = np.minimum.accumulate(vals) if len(vals) else vals
    ax1.semilogy(np.arange(len(vals)), vals, ".", alpha=0.4, label="trial")
    ax1.semilogy(np.arange(len(vals)), best, "-", label="best so far")
    ax1.set_xlabel("trial")
    ax1.set_ylabel(f"mean {metric} (training seeds)")
    ax1.legend()
    ax1.grid(True, which="both", alpha=0.3)
    wall = np.array([float(t["wall"]) if t["wall"] != "" else np.nan for t in trials])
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
    key = summary.get("key", "gains")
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

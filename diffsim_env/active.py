"""Active-learning gain tuning as one loop (``diffsim active``): choose an experiment, run it on
the robot, identify, retune, predict what the deployed controller will cost.

Each round ``k = 1 .. budget``:

1. **Choose** the next experiment among ``candidates`` tracks drawn as ``diffsim design``
   draws them (the model's, else the task's ``randomize.track`` settings, else
   random_tracks'), driven by the current belief's controller. Criterion ``C``
   (default): the candidate after which the tuned controller's cost is predicted to be least
   uncertain, ``g^T (F_prior + F_c)^-1 g`` with ``g`` the exact gradient of the task's cost
   with respect to the robot's and sensors' parameters (``diffsim_env.sensitivities``) and
   ``F`` the Fisher information (``src/design.rs``); ``D``: the D-optimal one after the
   information so far; ``random``: one at random (the benchmark's control).
2. **Run** it on the plant, which returns a log CSV (the columns ``diffsim identify`` reads).
3. **Identify** the robot (wheel radius, base, motor lag, slip) and the sensors' noise levels
   from every log so far (maximum likelihood, ``src/identify.rs``).
4. **Retune** the gains for the task on the identified model (:func:`diffsim_env.tune.fit`,
   warm-started from the previous round's gains, on common random numbers).
5. **Predict** the deployed controller's cost with its uncertainty: the task run with the
   tuned gains and the identified model in the estimator, on robots drawn from the posterior
   (the estimate's Gaussian with its Fisher covariance).

Round 0 is the controller tuned on the model alone (no experiment). The loop stops at the
budget, or when the predicted gain of one more experiment (the drop of the predicted cost's
standard deviation the best candidate promises, relative to the cost) falls below
``stop_below``.

**Plants.** A problem file (a simulated robot: its robot and ``sensors:`` sections are the
hidden truth, read only to drive experiments and, in the summary, to score the deployed
controller on fresh seeds), a command (run as ``COMMAND EXPERIMENT.yaml``, it drives the track
and prints the path of the log it wrote as its last line of output), or a Python callable
``f(experiment_path) -> log_path``. A plant that fails (exit status, missing log or columns,
time-out) raises :class:`PlantError` naming the round; the rounds already done stay in the
output directory.

**Task.** What the gains are for: a problem file (default: the model's own track). A task's
robot and noise randomization is dropped (the plant is one robot: the identified one replaces
them); its track and start-heading randomization is kept.

    diffsim active --plant hidden.yaml --problem model.yaml --budget 3 --output results/active
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import shlex
import shutil
import signal
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from diffsim_env import _core
from diffsim_env import design as _design
from diffsim_env.identify import (
    DEFAULT_PARAMETERS,
    EXPERIMENT_COLUMNS,
    NOISE_PARAMETERS,
    LogError,
    identified_problem,
    identify,
    read_log,
)
from diffsim_env.problem import ProblemLike, load_problem
from diffsim_env.stats import mean_ci
from diffsim_env.tune import COSTS, fit, training_seeds
from diffsim_env.vector import batch_rollout

#: What the loop identifies: the robot's four and the sensors' three noise levels.
PARAMETERS: tuple[str, ...] = (*DEFAULT_PARAMETERS, *NOISE_PARAMETERS)
#: The bundled problem whose track randomization candidates are drawn with when neither the
#: model nor the task has one.
DEFAULT_TRACK_PROBLEM = "random_tracks"
CRITERIA = ("C", "D", "random")
#: Seeds: candidate tracks, simulated-plant episodes, posterior prediction, true cost. Far
#: apart, and far from training (``seed * 10**6 ..``) and evaluation (13e9 ..).
CANDIDATE_SEED0 = 21_000_000_000
PLANT_SEED0 = 22_000_000_000
PREDICT_SEED0 = 23_000_000_000
TRUE_SEED0 = 24_000_000_000
#: Most candidates per round and experiments per loop (the seed strides above: candidate
#: tracks ``seed * 10_000 + round * 100 + i``, plant episodes ``seed * 1000 + round``).
MAX_CANDIDATES = 100
MAX_BUDGET = 99
#: Seconds a plant command may take per experiment.
PLANT_TIMEOUT = 600.0


class PlantError(RuntimeError):
    """A plant that could not run an experiment (names the round)."""


class ActiveError(ValueError):
    """A bad argument of the loop (names it)."""


# ---------------------------------------------------------------------------------------------
# Plants


class SimulatedPlant:
    """A simulated robot: ``problem``'s robot and ``sensors:`` sections are the truth; the
    experiment's track, controller and estimator are what the loop sends."""

    def __init__(self, problem: ProblemLike):
        self.problem = load_problem(problem)
        if self.problem.randomized:
            raise ActiveError(
                "plant: has a randomize: section; a plant is one robot (give its own problem)"
            )
        self.robot = self.problem.to_dict()["robot"]
        self.sensors = self.problem.sensor_noise
        self.seed = 0

    def true_model(self) -> Any:
        """The truth as a belief: the robot, the estimator's model set to it, the filter
        assuming the true noise (what gains tuned "on the true robot with the true model"
        are tuned on)."""
        d = self.problem.to_dict()
        d.pop("sensors", None)
        d["estimator"] = {
            **d["estimator"],
            "wheel_radius": self.robot["wheel_radius"],
            "base_diameter": self.robot["base_diameter"],
            **self.sensors,
        }
        return _core.Problem.from_dict(d)

    def on(self, problem: Any) -> Any:
        """``problem`` on this robot: its robot and true sensor noise replaced."""
        d = load_problem(problem).to_dict()
        d["robot"] = dict(self.robot)
        d["sensors"] = dict(self.sensors)
        return _core.Problem.from_dict(d)

    def __call__(self, experiment: Path, log: Path, round_: int) -> Path:
        from diffsim_env.cli import write_log_csv
        from diffsim_env.simulator import Simulator

        sim = Simulator(self.on(experiment), seed=PLANT_SEED0 + self.seed * 1000 + round_)
        sim.run()
        write_log_csv(log, sim.log())
        return log


class CommandPlant:
    """A command that drives a real (or any) robot: run as ``COMMAND EXPERIMENT.yaml``; the
    last line it prints is the path of the log CSV it wrote."""

    def __init__(self, command: str, timeout: float = PLANT_TIMEOUT):
        self.argv = shlex.split(command)
        if not self.argv:
            raise ActiveError("plant: an empty command")
        self.timeout = timeout

    def __call__(self, experiment: Path, log: Path, round_: int) -> Path:
        try:
            # A session of its own, so that a time-out stops the command's children too (a
            # shell script's robot driver), not only the command.
            proc = subprocess.Popen(
                [*self.argv, str(experiment)],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                start_new_session=True,
            )
        except OSError as e:
            raise PlantError(f"round {round_}: the plant command cannot run: {e}") from None
        try:
            stdout, stderr = proc.communicate(timeout=self.timeout)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
            raise PlantError(
                f"round {round_}: the plant command took longer than {self.timeout:g} s"
            ) from None
        r = subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)
        if r.returncode != 0:
            last = (r.stderr.strip().splitlines() or ["no output"])[-1]
            raise PlantError(
                f"round {round_}: the plant command exited with status {r.returncode}: {last}"
            )
        lines = [line.strip() for line in r.stdout.splitlines() if line.strip()]
        if not lines:
            raise PlantError(f"round {round_}: the plant command printed no log path")
        path = Path(lines[-1])
        if not path.is_absolute():
            path = experiment.parent / path if not path.exists() else path
        return path


class CallablePlant:
    """A Python callable ``f(experiment_path) -> log_path``."""

    def __init__(self, fn: Callable[[Path], Any]):
        self.fn = fn

    def __call__(self, experiment: Path, log: Path, round_: int) -> Path:
        try:
            out = self.fn(experiment)
        except Exception as e:
            raise PlantError(f"round {round_}: the plant raised {type(e).__name__}: {e}") from e
        if out is None:
            raise PlantError(f"round {round_}: the plant returned no log path")
        return Path(out)


def make_plant(plant: Any, timeout: float = PLANT_TIMEOUT) -> Any:
    """A plant from a problem (file, bundled name, dict or ``Problem``: simulated), a command
    string, or a callable."""
    if isinstance(plant, SimulatedPlant | CommandPlant | CallablePlant):
        return plant
    if isinstance(plant, _core.Problem | dict):
        return SimulatedPlant(plant)
    if isinstance(plant, Path):
        return SimulatedPlant(plant)
    if isinstance(plant, str):
        # One word naming a YAML file or a bundled problem: a simulated robot. Anything else
        # (words with arguments, an executable) is a command.
        word = plant.strip()
        if len(word.split()) == 1 and (
            Path(word).suffix in (".yaml", ".yml") or (_is_bundled(word) and not shutil.which(word))
        ):
            return SimulatedPlant(word)
        return CommandPlant(plant, timeout)
    if callable(plant):
        return CallablePlant(plant)
    raise ActiveError(
        f"plant: expected a problem file, a command or a callable, got {type(plant).__name__}"
    )


def _is_bundled(name: str) -> bool:
    from diffsim_env.problem import bundled_problems

    return name in bundled_problems()


# ---------------------------------------------------------------------------------------------
# Problems the loop builds


def _strip_randomize(d: dict[str, Any]) -> dict[str, Any]:
    """A problem dict with only its track and start-heading randomization."""
    r = {k: v for k, v in (d.get("randomize") or {}).items() if k in ("track", "start_heading")}
    d = dict(d)
    d.pop("randomize", None)
    if r:
        d["randomize"] = r
    return d


def task_on(task: Any, belief: Any, gains: list[float] | None = None) -> Any:
    """``task`` with ``belief``'s robot and estimator (its start kept), no separate sensors
    section, only track randomization, and ``gains``."""
    d = _strip_randomize(task.to_dict())
    b = belief.to_dict()
    d["robot"] = b["robot"]
    est = dict(b["estimator"])
    est.pop("start", None)
    if "start" in d["estimator"]:
        est["start"] = d["estimator"]["start"]
    d["estimator"] = est
    d.pop("sensors", None)
    if gains is not None:
        d["controller"] = {**d["controller"], "gains": list(gains)}
    return _core.Problem.from_dict(d)


def _design_problem(belief: Any, track: dict[str, Any], gains: list[float]) -> Any:
    """The belief with ``gains`` and a track-only randomization, to draw candidates from."""
    d = belief.to_dict()
    d.pop("randomize", None)
    d["randomize"] = {"track": track}
    d["controller"] = {**d["controller"], "gains": list(gains)}
    return _core.Problem.from_dict(d)


def _track_settings(model: Any, task: Any) -> dict[str, Any]:
    for p in (model, task):
        t = (p.to_dict().get("randomize") or {}).get("track")
        if t:
            return t
    return load_problem(DEFAULT_TRACK_PROBLEM).to_dict()["randomize"]["track"]


# ---------------------------------------------------------------------------------------------
# Posterior quantities


def _posterior(res: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """The fitted values of :data:`PARAMETERS` and their covariance (unbounded entries at 0,
    with a 100 % relative variance on the diagonal)."""
    v = np.array(res["values"], dtype=float)
    cov = np.array(
        [[np.nan if c is None else c for c in row] for row in res["covariance"]], dtype=float
    )
    bad = ~np.isfinite(np.diag(cov))
    cov = np.where(np.isfinite(cov), cov, 0.0)
    cov[bad, bad] = v[bad] ** 2
    return v, cov


#: The core's parameter registry by name: where each of :data:`PARAMETERS` goes in a problem
#: (its section and fields), its schema range (a posterior draw must be a valid robot) and the
#: sensitivity parameters it moves.
_REGISTRY: dict[str, dict[str, Any]] = {f["name"]: f for f in _core.parameter_registry()}


def _robot_from(values: np.ndarray, belief: Any) -> dict[str, Any]:
    """A plant (robot and sensors sections) of values of :data:`PARAMETERS`, each clipped into
    its schema range."""
    out: dict[str, Any] = {"robot": dict(belief.to_dict()["robot"]), "sensors": {}}
    for name, v in zip(PARAMETERS, values, strict=True):
        entry = _REGISTRY[name]
        lo, hi = entry["range"]
        for f in entry["fields"]:
            out[entry["section"]][f] = float(min(max(v, lo), hi))
    return out


def _cost_gradient(problem: Any, gains: list[float], seeds: np.ndarray, metric: str) -> np.ndarray:
    """``d cost / d parameter`` of :data:`PARAMETERS` (mean over ``seeds``): the true robot's
    parameters with the estimator's model held, and the noise levels. The core differentiates
    the noise of a problem without a ``sensors:`` section, where the filter's assumed noise
    and the sensors' are one number: that derivative moves both (an approximation of the
    derivative by the true noise alone, with the filter held)."""
    from diffsim_env.sensitivity import sensitivities

    # Each identified parameter as the sensitivity parameters it moves (slip: both wheels).
    moves = {p: list(_REGISTRY[p]["moves"]) for p in PARAMETERS}
    names = [n for p in PARAMETERS for n in moves[p]]
    s = sensitivities(problem, names, seeds, gains=gains)
    m = list(s["metric_names"]).index(metric)
    j = dict(zip(names, np.asarray(s["metrics_jac"])[:, m, :].mean(axis=0), strict=True))
    return np.array([sum(j[n] for n in moves[p]) for p in PARAMETERS])


# ---------------------------------------------------------------------------------------------
# The loop


def active_tune(
    plant: Any,
    problem: ProblemLike,
    task: ProblemLike | None = None,
    budget: int = 3,
    seed: int = 0,
    output: str | Path | None = "results/active",
    criterion: str = "C",
    candidates: int = 16,
    realizations: int = 16,
    trials: int = 40,
    sampler: str = "gradient",
    cost: str = "aligned",
    stop_below: float | None = None,
    posterior_draws: int = 8,
    predict_seeds: int = 16,
    true_seeds: int = 200,
    plant_timeout: float = PLANT_TIMEOUT,
    pdf: bool = True,
    say: Callable[[str], None] = lambda _m: None,
) -> dict[str, Any]:
    """Run the active-learning loop (see the module docstring); returns the summary.

    Args:
        plant: a problem (simulated robot), a command, or a callable (see :func:`make_plant`).
        problem: the starting belief (the nominal robot): a ``kf`` problem without a
            ``randomize:`` section other than ``track``.
        task: what the gains are for (default: ``problem``'s own track).
        budget: most experiments on the plant (>= 1).
        seed: the loop's seed (candidate tracks, tuning realizations, plant episodes).
        output: directory for ``tuned.yaml``, ``summary.json``, ``rounds.csv``, the
            experiments and their logs, ``active.pdf``; ``None``: a temporary directory
            (nothing kept).
        criterion: ``C`` (the tuned cost's uncertainty), ``D`` or ``random``.
        candidates: candidate tracks per round.
        realizations: the tuning's common random numbers (and the cost gradient's seeds).
        trials: the tuner's evaluations per round.
        sampler: the tuner (see :func:`diffsim_env.tune.fit`): the gradient sampler by
            default, the one that wins at equal wall time (scripts/bench_tune.py).
        cost: ``aligned`` or ``legacy``.
        stop_below: stop when one more experiment is predicted to lower the predicted cost's
            standard deviation by less than this fraction of the cost (``None``: never).
        posterior_draws: robots drawn from the posterior for the predicted cost.
        predict_seeds: seeds per robot of the predicted cost.
        true_seeds: seeds of the true cost (simulated plants only).
        plant_timeout: seconds a plant command may take.
        pdf: write ``active.pdf``.

    Returns:
        the summary written to ``summary.json``: ``rounds`` (``round``, ``experiments``,
        ``experiment``, ``estimates`` (value, std, ci95), ``noise``, ``gains``,
        ``predicted_cost`` (mean, std, ci95), ``predicted_gain``, ``true_cost``),
        ``stopped`` (why), ``wall_seconds``.
    """
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
        raise ActiveError(f"budget: must be an integer >= 1, got {budget!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**32:
        raise ActiveError(f"seed: must be an integer in [0, 2**32), got {seed!r}")
    if criterion not in CRITERIA:
        raise ActiveError(f"criterion: expected one of {', '.join(CRITERIA)}, got {criterion!r}")
    if budget > MAX_BUDGET:
        raise ActiveError(f"budget: at most {MAX_BUDGET}, got {budget}")
    for name, v, lo in (
        ("candidates", candidates, 2),
        ("realizations", realizations, 1),
        ("trials", trials, 1),
        ("posterior_draws", posterior_draws, 2),
        ("predict_seeds", predict_seeds, 1),
        ("true_seeds", true_seeds, 2),
    ):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise ActiveError(f"{name}: must be an integer >= {lo}, got {v!r}")
    if candidates > MAX_CANDIDATES:
        raise ActiveError(f"candidates: at most {MAX_CANDIDATES}, got {candidates}")
    if cost not in COSTS:
        raise ActiveError(f"cost: expected one of {', '.join(COSTS)}, got {cost!r}")
    if not (isinstance(plant_timeout, int | float) and plant_timeout > 0):
        raise ActiveError(f"plant_timeout: must be a number > 0, got {plant_timeout!r}")
    if stop_below is not None and not (np.isfinite(stop_below) and stop_below >= 0):
        raise ActiveError(f"stop_below: must be a number >= 0, got {stop_below!r}")
    metric = COSTS[cost]
    t0 = time.perf_counter()
    model = load_problem(problem)
    d = model.to_dict()
    if d["estimator"]["type"] != "kf":
        raise ActiveError(
            "problem: estimator.type must be kf (identification needs pose measurements)"
        )
    if model.controller_type != "geometric":
        raise ActiveError("problem: the loop tunes the geometric controller's gains")
    extra = sorted(set(d.get("randomize") or {}) - {"track", "start_heading"})
    if extra:
        raise ActiveError(
            f"problem: randomize.{extra[0]}: the starting belief is one robot (only track and "
            "start_heading randomization, for candidate experiments, may be given)"
        )
    nominal = _core.Problem.from_dict({k: v for k, v in d.items() if k != "randomize"})
    task_p = load_problem(task) if task is not None else nominal
    if task_p.controller_type != "geometric":
        raise ActiveError("task: the loop tunes the geometric controller's gains (controller.type)")
    if task_p.dt != nominal.dt:
        raise ActiveError(
            f"task: time_step {task_p.dt:g} s is not the problem's {nominal.dt:g} s (the "
            "identified encoder noise is per tick)"
        )
    track = _track_settings(model, task_p)
    plant_fn = make_plant(plant, plant_timeout)
    if isinstance(plant_fn, SimulatedPlant):
        plant_fn.seed = seed

    tmp = None
    if output is None:
        tmp = tempfile.TemporaryDirectory()
        out = Path(tmp.name)
    else:
        out = Path(output)
    exp_dir = out / "experiments"
    exp_dir.mkdir(parents=True, exist_ok=True)

    train = training_seeds(seed, realizations)
    predict = np.arange(predict_seeds, dtype=np.uint64) + np.uint64(PREDICT_SEED0)
    truth_seeds = np.arange(true_seeds, dtype=np.uint64) + np.uint64(TRUE_SEED0)
    rng = np.random.default_rng([seed, 0xAC71E])
    summary: dict[str, Any] = {
        "plant": str(plant) if isinstance(plant, str | Path) else type(plant_fn).__name__,
        "problem": str(problem) if isinstance(problem, str | Path) else "problem",
        "task": str(task)
        if isinstance(task, str | Path)
        else ("problem" if task is None else "task"),
        "budget": budget,
        "seed": seed,
        "criterion": criterion,
        "candidates": candidates,
        "parameters": list(PARAMETERS),
        "metric": metric,
        "rounds": [],
        "stopped": None,
    }

    def tune_on(belief: Any, start: list[float] | None) -> dict[str, Any]:
        return fit(
            task_on(task_p, belief),
            train,
            cost=cost,
            sampler=sampler,
            trials=trials,
            start=start,
            seed=seed,
        )

    def true_cost(belief: Any, gains: list[float]) -> dict[str, Any] | None:
        if not isinstance(plant_fn, SimulatedPlant):
            return None
        deployed = plant_fn.on(task_on(task_p, belief, gains))
        c = batch_rollout(deployed, None, truth_seeds)[metric][0]
        m, lo, hi = mean_ci(c)
        return {"mean": m, "ci95": [lo, hi], "seeds": [int(truth_seeds[0]), int(truth_seeds[-1])]}

    def predicted_cost(belief: Any, gains: list[float], fitres: dict[str, Any] | None):
        deployed = task_on(task_p, belief, gains)
        if fitres is None:
            c = batch_rollout(deployed, None, predict)[metric][0]
            return {"mean": float(c.mean()), "std": None, "ci95": None}
        v, cov = _posterior(fitres)
        lo_bound = np.maximum(v * 1e-3, 1e-9)
        draws = rng.multivariate_normal(v, cov, size=posterior_draws, method="eigh")
        draws = np.maximum(draws, lo_bound)
        base = deployed.to_dict()
        per = []
        for x in draws:
            dd = {**base, **_robot_from(x, deployed)}
            per.append(float(batch_rollout(dd, None, predict)[metric][0].mean()))
        per_a = np.array(per)
        return {
            "mean": float(per_a.mean()),
            "std": float(per_a.std(ddof=1)),
            "ci95": [float(np.quantile(per_a, 0.025)), float(np.quantile(per_a, 0.975))],
        }

    def write_round_files(belief: Any, gains: list[float]) -> None:
        """The last finished round's controller, summary and table."""
        tuned = task_on(task_p, belief, gains)
        (out / "tuned.yaml").write_text(
            f"# Deployed controller of round {len(summary['rounds']) - 1} of diffsim active "
            f"(identified robot and model, tuned gains)\n" + tuned.to_yaml()
        )
        summary["wall_seconds"] = time.perf_counter() - t0
        (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False))
        _write_rounds_csv(out / "rounds.csv", summary)

    # Round 0: the model alone.
    say("round 0: tuning on the model")
    tuned = tune_on(nominal, None)
    gains = list(tuned["values"])
    belief = nominal
    summary["rounds"].append(
        {
            "round": 0,
            "experiments": 0,
            "experiment": None,
            "estimates": None,
            "noise": None,
            "gains": gains,
            "training_cost": tuned["cost"],
            "predicted_cost": predicted_cost(belief, gains, None),
            "predicted_gain": None,
            "true_cost": true_cost(belief, gains),
            "wall_seconds": time.perf_counter() - t0,
        }
    )
    write_round_files(belief, gains)
    # The last finished round's (belief, gains): what tuned.yaml holds, whatever fails later.
    done = (belief, gains)
    logs: list[Path] = []
    fitres: dict[str, Any] | None = None
    try:
        for k in range(1, budget + 1):
            say(f"round {k}: choosing an experiment")
            dp = _design_problem(belief, track, gains)
            cand_seed = CANDIDATE_SEED0 + seed * 10_000 + k * 100
            prior = None if fitres is None else np.asarray(fitres["fim"], dtype=float)
            # The cost's gradient: the C criterion's weight, and the stopping rule's.
            grad = (
                _cost_gradient(task_on(task_p, belief), gains, train, metric)
                if criterion == "C" or stop_below is not None
                else None
            )
            ranked = _design.rank(
                dp,
                candidates,
                PARAMETERS,
                "D" if criterion == "random" else criterion,
                cand_seed,
                # random: ranked only to draw the candidates (and, with a gradient, their
                # predicted variances); the pick ignores the ranking.
                1 if criterion == "random" else 2,
                prior,
                grad,
            )
            pick = int(rng.integers(candidates)) if criterion == "random" else ranked["order"][0]
            gain_pred = _predicted_gain(ranked, pick, prior, summary["rounds"][-1])
            summary["rounds"][-1]["predicted_gain"] = gain_pred
            if (
                stop_below is not None
                and gain_pred is not None
                and gain_pred < stop_below
                and fitres is not None
            ):
                summary["stopped"] = (
                    f"round {k}: one more experiment is predicted to lower the cost's "
                    f"uncertainty by {100 * gain_pred:.2g} % (< {100 * stop_below:g} %)"
                )
                break
            exp_path = exp_dir / f"round_{k}.yaml"
            exp_path.write_text(
                f"# Experiment of round {k} ({ranked['labels'][pick]}, criterion {criterion})\n"
                + ranked["candidates"][pick].to_yaml()
            )
            say(f"round {k}: running {exp_path.name} on the plant")
            kept = exp_dir / f"round_{k}.csv"
            log_path = Path(plant_fn(exp_path, kept, k))
            _check_plant_log(log_path, k, model.dt)
            if log_path.resolve() != kept.resolve():
                shutil.copyfile(log_path, kept)
            logs.append(kept)
            say(f"round {k}: identifying from {len(logs)} log(s)")
            try:
                fitres = identify(nominal, logs, PARAMETERS)
            except ValueError as e:
                raise PlantError(f"round {k}: the logs cannot be identified: {e}") from e
            belief = identified_problem(nominal, fitres)
            say(f"round {k}: retuning")
            tuned = tune_on(belief, gains)
            gains = list(tuned["values"])
            summary["rounds"].append(
                {
                    "round": k,
                    "experiments": k,
                    "experiment": {
                        "file": str(exp_path),
                        "log": str(kept),
                        "label": ranked["labels"][pick],
                        "score": ranked["scores"][pick],
                        "best_score": max(ranked["scores"]),
                    },
                    "estimates": fitres["estimates"],
                    "noise": fitres["noise"],
                    "converged": fitres["converged"],
                    "warnings": fitres["warnings"],
                    "gains": gains,
                    "training_cost": tuned["cost"],
                    "predicted_cost": predicted_cost(belief, gains, fitres),
                    "predicted_gain": None,
                    "true_cost": true_cost(belief, gains),
                    "wall_seconds": time.perf_counter() - t0,
                }
            )
            done = (belief, gains)
            write_round_files(*done)
        if summary["stopped"] is None:
            summary["stopped"] = f"budget of {budget} experiment(s) used"
    finally:
        write_round_files(*done)
        if pdf:
            from diffsim_env.viz.active import write_active_pdf

            write_active_pdf(out / "active.pdf", summary)
        if tmp is not None:
            tmp.cleanup()
    return summary


def _predicted_gain(
    ranked: dict[str, Any], pick: int, prior: np.ndarray | None, last: dict[str, Any]
) -> float | None:
    """The drop of the predicted cost's standard deviation (linearized, ``sqrt(g^T F^-1 g)``
    before and after the chosen experiment, from the core's design), relative to the
    predicted cost; ``None`` before the first experiment or without a gradient."""
    before, after = ranked["variance_before"][pick], ranked["variance_after"][pick]
    cost = last["predicted_cost"]["mean"]
    if prior is None or before is None or after is None or not cost > 0:
        return None
    return (math.sqrt(max(before, 0.0)) - math.sqrt(max(after, 0.0))) / cost


def _check_plant_log(path: Path, round_: int, dt: float) -> None:
    """The plant's log exists and has what identification reads (columns, time step, finite
    numbers): a :class:`PlantError` naming the round otherwise."""
    from diffsim_env.identify import experiment_array

    if not path.is_file():
        raise PlantError(f"round {round_}: the plant's log {path} does not exist")
    try:
        experiment_array(read_log(path), dt, str(path))
    except LogError as e:
        raise PlantError(f"round {round_}: {e}") from e


def _write_rounds_csv(path: Path, summary: dict[str, Any]) -> None:
    names = summary["parameters"]
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            [
                "round",
                "experiments",
                "experiment",
                *[f"{n}" for n in names],
                *[f"{n} std" for n in names],
                *[f"gain {i}" for i in range(7)],
                "predicted_cost",
                "predicted_cost_std",
                "predicted_gain",
                "true_cost",
                "true_cost_lo",
                "true_cost_hi",
            ]
        )
        for r in summary["rounds"]:
            est = r["estimates"] or {}
            vals = [est[n]["value"] if n in est else "" for n in names]
            stds = [est[n]["std"] if n in est and est[n]["std"] is not None else "" for n in names]
            pc, tc = r["predicted_cost"], r["true_cost"]
            w.writerow(
                [
                    r["round"],
                    r["experiments"],
                    (r["experiment"] or {}).get("label", ""),
                    *vals,
                    *stds,
                    *r["gains"],
                    pc["mean"],
                    "" if pc["std"] is None else pc["std"],
                    "" if r["predicted_gain"] is None else r["predicted_gain"],
                    "" if tc is None else tc["mean"],
                    "" if tc is None else tc["ci95"][0],
                    "" if tc is None else tc["ci95"][1],
                ]
            )


__all__ = [
    "EXPERIMENT_COLUMNS",
    "PARAMETERS",
    "ActiveError",
    "CallablePlant",
    "CommandPlant",
    "PlantError",
    "SimulatedPlant",
    "active_tune",
    "make_plant",
    "task_on",
]

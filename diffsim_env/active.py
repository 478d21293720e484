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
3. **Identify** the robot (wheel radius, base, motor lag, slip, actuation delay) and the
   sensors' noise levels from every log so far (maximum likelihood, ``src/identify.rs``);
   where that model fails its model check or is not pinned down, the model grows: a
   second-order motor (``robot.motor_damping``) is fitted too, and kept if it passes
   (:data:`GROWN`). A model whose parameters
   the logs could not pin down (a "not identifiable" warning, or an estimate held at a bound
   of its schema range) or whose fit did not converge is not deployed: the loop stops with
   an :class:`UnidentifiedError` naming the round and the parameters, unless
   ``allow_unidentified``. A model that fails its model check (the logs are not what it
   would produce: a robot of another structure, a driver's mistake) is not deployed either:
   a :class:`MismatchError` names the failed tests and what they suggest, unless
   ``allow_mismatch``.
4. **Retune** the gains for the task on the identified model (:func:`diffsim_env.tune.fit`,
   warm-started from the previous round's gains, on common random numbers).
5. **Predict** the deployed controller's cost with its uncertainty: the task run with the
   tuned gains and the identified model in the estimator, on robots drawn from the posterior
   (the estimate's Gaussian with its Fisher covariance).

Round 0 is the controller tuned on the model alone (no experiment). The loop stops at the
budget, or when the predicted gain of one more experiment (the drop of the predicted cost's
standard deviation the best candidate promises, relative to the cost) falls below
``stop_below``.

**Plants** (:mod:`diffsim_env.plant`). A problem file (a simulated robot: its robot and
``sensors:`` sections are the hidden truth, read only to drive experiments and, in the
summary, to score the deployed controller on fresh seeds), a command (run as ``COMMAND
EXPERIMENT.yaml`` in a process group of its own, it drives the track and prints the path of
the log it wrote as its last line of output; every way the loop stops stops that group
first), or a Python callable ``f(experiment_path) -> log_path``. A plant that fails (exit
status, a missing, irregular, non-text, oversized or malformed log, time-out) raises
:class:`PlantError` naming the round; the rounds already done stay in the output directory.

**Outputs.** A directory that already holds a run (any of :data:`OUTPUTS`) is refused, or,
with ``overwrite``, the files that run wrote are removed before the new one starts (its four
files and, under ``experiments/``, :data:`OWN_EXPERIMENT_FILES`): runs never mix, and a
user's own file beside them stays. A directory whose files are not an active run's (another
tool's ``tuned.yaml`` or ``summary.json``, a symbolic link) is refused even with
``overwrite``. A run that fails says why in ``summary.json``'s ``stopped``; a failure to
write its final files never replaces the error that stopped it (it is a note on it).
Every file is replaced whole (written beside, then renamed): an interrupt leaves the last
finished round's files, never a partial one.

**Task.** What the gains are for: a problem file (default: the model's own track). A task's
robot and noise randomization is dropped (the plant is one robot: the identified one replaces
them); its track and start-heading randomization is kept.

    diffsim active --plant hidden.yaml --problem model.yaml --budget 3 --output results/active
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import json
import math
import os
import re
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

import diffsim_env._core as _core
from diffsim_env import design as _design
from diffsim_env._args import is_int, is_real
from diffsim_env.identify import (
    DEFAULT_PARAMETERS,
    DELAY_PARAMETER,
    EXPERIMENT_COLUMNS,
    NOISE_PARAMETERS,
    LogError,
    identified_problem,
    identify,
    read_log,
    unidentified,
)
from diffsim_env.logs import replaced_whole, strict_json, write_text_whole
from diffsim_env.plant import (
    MAX_PLANT_TIMEOUT,
    PLANT_SEED0,
    PLANT_TIMEOUT,
    ActiveError,
    CallablePlant,
    CommandPlant,
    PlantError,
    SimulatedPlant,
    make_plant,
)
from diffsim_env.problem import ProblemLike, load_problem
from diffsim_env.stats import mean_ci
from diffsim_env.tune import COSTS, SAMPLERS, fit, training_seeds
from diffsim_env.vector import batch_rollout

#: What the loop identifies: the robot's four and the sensors' three noise levels (the
#: continuous parameters: the design, the posterior and the cost gradient are over these), and
#: the actuation delay, profiled (:data:`IDENTIFIED`).
PARAMETERS: tuple[str, ...] = (*DEFAULT_PARAMETERS, *NOISE_PARAMETERS)
IDENTIFIED: tuple[str, ...] = (*PARAMETERS, DELAY_PARAMETER)
#: The grown model the loop tries when the first-order one fails its model check (or is not
#: pinned down): a second-order motor too. It is kept only if it passes.
MOTOR_DAMPING = "robot.motor_damping"
GROWN: tuple[str, ...] = (*IDENTIFIED, MOTOR_DAMPING)
#: The bundled problem whose track randomization candidates are drawn with when neither the
#: model nor the task has one.
DEFAULT_TRACK_PROBLEM = "random_tracks"
CRITERIA = ("C", "D", "random")
#: Seeds: candidate tracks, simulated-plant episodes (:data:`diffsim_env.plant.PLANT_SEED0`),
#: posterior prediction, true cost. Far apart, and far from training (``seed * 10**6 ..``)
#: and evaluation (13e9 ..).
CANDIDATE_SEED0 = 21_000_000_000
PREDICT_SEED0 = 23_000_000_000
TRUE_SEED0 = 24_000_000_000
#: Most candidates per round and experiments per loop (the seed strides above: candidate
#: tracks ``seed * 10_000 + round * 100 + i``, plant episodes ``seed * 1000 + round``).
MAX_CANDIDATES = 100
MAX_BUDGET = 99
#: Most tuning realizations, tuner evaluations per round, posterior robots, seeds per
#: posterior robot and true-cost seeds (each bounds the work and memory of a round).
MAX_REALIZATIONS = 1024
MAX_TRIALS = 1000
MAX_POSTERIOR_DRAWS = 1000
MAX_PREDICT_SEEDS = 10_000
MAX_TRUE_SEEDS = 100_000
#: What the loop writes into its output directory.
OUTPUTS = ("tuned.yaml", "summary.json", "rounds.csv", "active.pdf", "experiments")
#: What ``overwrite`` removes of a previous run under ``experiments/``: the loop's experiments
#: and the logs it keeps beside them (``round_K.yaml``, ``round_K.csv``), and the logs a
#: plant command writes beside its experiment (``round_K_*.csv``, as the example plant's
#: ``round_K_robot.csv``); anything else there is left alone.
OWN_EXPERIMENT_FILES = re.compile(r"round_[0-9]+(\.yaml|\.csv|_[^/]*\.csv)")
#: The temporary files :func:`diffsim_env.logs.replaced_whole` writes beside an output
#: (``.NAME.XXXXXXXX.part``), which only a killed run leaves.
_PART = re.compile(
    r"\.(tuned\.yaml|summary\.json|rounds\.csv|active\.pdf|round_[0-9]+\.(yaml|csv))\..+\.part"
)
#: How each of the loop's files begins (what tells an active run's directory from another
#: tool's, such as ``diffsim tune``'s ``tuned.yaml`` and ``summary.json``).
_TUNED_HEAD = "# Deployed controller of round "
_ROUNDS_HEAD = "round,experiments,experiment,"
_SUMMARY_KEYS = ("plant", "problem", "task", "budget", "criterion", "candidates", "rounds")
#: Held (locked) by the run writing into an output directory, removed when it ends.
LOCK_FILE = ".diffsim-active.lock"
#: Largest ``summary.json`` read to tell an active run's directory (a run's is far smaller).
MAX_SUMMARY_BYTES = 64 << 20


class UnidentifiedError(RuntimeError):
    """The logs of a round could not pin down the model's parameters: it is not deployed
    (names the round and the parameters; ``warnings`` holds the identification's warnings)."""

    def __init__(self, message: str, warnings: list[str]):
        super().__init__(message)
        self.warnings = warnings


class MismatchError(UnidentifiedError):
    """The identified model failed its model check (the logs are not what it would
    produce): it is not deployed (names the round, the failed tests and what they suggest)."""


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


def _of_parameters(res: dict[str, Any], key: str) -> np.ndarray:
    """``values`` (a vector) or ``covariance``/``fim`` (a matrix) of an identification,
    restricted to :data:`PARAMETERS` (a grown model's motor damping is held at its estimate:
    the design, the posterior and the cost gradient are over the loop's parameters)."""
    idx = [res["params"].index(n) for n in PARAMETERS]
    a = np.array(
        [np.nan if c is None else c for c in res[key]]
        if key == "values"
        else [[np.nan if c is None else c for c in row] for row in res[key]],
        dtype=float,
    )
    return a[idx] if a.ndim == 1 else a[np.ix_(idx, idx)]


def _posterior(res: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    """The fitted values of :data:`PARAMETERS` and their covariance (unbounded entries at 0,
    with a 100 % relative variance on the diagonal)."""
    v = _of_parameters(res, "values")
    cov = _of_parameters(res, "covariance")
    bad = ~np.isfinite(np.diag(cov))
    cov = np.where(np.isfinite(cov), cov, 0.0)
    cov[bad, bad] = v[bad] ** 2
    return v, cov


#: The core's parameter registry by name: where each of :data:`PARAMETERS` goes in a problem
#: (its section and fields), its schema range (a posterior draw must be a valid robot) and the
#: sensitivity parameters it moves.
_REGISTRY: dict[str, dict[str, Any]] = {f["name"]: f for f in _core.parameter_registry()}


def _structure(problem: Any) -> tuple[Any, Any]:
    """A robot's structure: its actuation delay and motor damping (None: first order)."""
    r = problem.to_dict()["robot"]
    return (r.get("delay_ticks", 0), r.get("motor_damping"))


def _fits(res: dict[str, Any]) -> bool:
    """An identification that converged, pins its parameters down and passes its check."""
    return bool(res["converged"] and not unidentified(res) and res["model_check"]["model_fits"])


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


def _count(name: str, v: Any, lo: int, hi: int) -> int:
    """A count argument (NumPy integers too) in ``[lo, hi]``, as an int."""
    if not is_int(v):
        raise ActiveError(name, f"must be an integer in [{lo}, {hi}], got {v!r}")
    if not lo <= int(v) <= hi:
        raise ActiveError(name, f"must be in [{lo}, {hi}], got {int(v)}")
    return int(v)


def _check_arguments(a: dict[str, Any]) -> dict[str, Any]:
    """The loop's arguments checked (types first, then limits) and normalized, before any
    work and any output: an :class:`ActiveError` naming the first bad one."""
    out = dict(a)
    if not is_int(a["seed"]) or not 0 <= int(a["seed"]) < 2**32:
        raise ActiveError("seed", f"must be an integer in [0, 2**32), got {a['seed']!r}")
    out["seed"] = int(a["seed"])
    if a["criterion"] not in CRITERIA:
        raise ActiveError(
            "criterion", f"expected one of {', '.join(CRITERIA)}, got {a['criterion']!r}"
        )
    if a["cost"] not in COSTS:
        raise ActiveError("cost", f"expected one of {', '.join(COSTS)}, got {a['cost']!r}")
    if a["sampler"] not in SAMPLERS:
        raise ActiveError("sampler", f"expected one of {', '.join(SAMPLERS)}, got {a['sampler']!r}")
    for name, lo, hi in (
        ("budget", 1, MAX_BUDGET),
        ("candidates", 2, MAX_CANDIDATES),
        ("realizations", 1, MAX_REALIZATIONS),
        ("trials", 1, MAX_TRIALS),
        ("posterior_draws", 2, MAX_POSTERIOR_DRAWS),
        ("predict_seeds", 1, MAX_PREDICT_SEEDS),
        ("true_seeds", 2, MAX_TRUE_SEEDS),
    ):
        out[name] = _count(name, a[name], lo, hi)
    t = a["plant_timeout"]
    if not (is_real(t) and math.isfinite(t) and 0 < t <= MAX_PLANT_TIMEOUT):
        raise ActiveError(
            "plant_timeout", f"must be a number of seconds in (0, {MAX_PLANT_TIMEOUT:g}], got {t!r}"
        )
    out["plant_timeout"] = float(t)
    sb = a["stop_below"]
    if sb is not None and not (is_real(sb) and math.isfinite(sb) and sb >= 0):
        raise ActiveError("stop_below", f"must be a finite number >= 0, got {sb!r}")
    for name in ("pdf", "overwrite", "allow_unidentified", "allow_mismatch"):
        if not isinstance(a[name], bool | np.bool_):
            raise ActiveError(name, f"expected True or False, got {a[name]!r}")
    if a["output"] is not None and not isinstance(a["output"], str | os.PathLike):
        raise ActiveError(
            "output", f"expected a directory path or None, got {type(a['output']).__name__}"
        )
    if a["output"] is not None and os.fspath(a["output"]) in ("", b""):
        raise ActiveError("output", "is empty: give a directory")
    if not callable(a["say"]):
        raise ActiveError("say", f"expected a callable taking a line, got {a['say']!r}")
    return out


def _load(arg: str, p: Any) -> Any:
    """A problem argument loaded; its errors name the argument (``problem``, ``task``)."""
    try:
        return load_problem(p)
    except (ValueError, TypeError, OSError) as e:
        raise ActiveError(arg, str(e).removeprefix("problem: ")) from None


def _problems(problem: ProblemLike, task: ProblemLike | None) -> tuple[Any, Any, Any, Any]:
    """The starting belief, its robot alone (no randomization), the task and the candidates'
    track settings, checked."""
    model = _load("problem", problem)
    d = model.to_dict()
    if d["estimator"]["type"] != "kf":
        raise ActiveError(
            "problem", "estimator.type must be kf (identification needs pose measurements)"
        )
    # The loop retunes the law's gains on the exact gradient: the law says whether it has one.
    if not model.differentiable:
        raise ActiveError(
            "problem",
            f"the loop tunes gains on their exact gradient, which controller.type "
            f"{model.controller_type} does not have (use the geometric controller)",
        )
    extra = sorted(set(d.get("randomize") or {}) - {"track", "start_heading"})
    if extra:
        raise ActiveError(
            "problem",
            f"randomize.{extra[0]}: the starting belief is one robot (only track and "
            "start_heading randomization, for candidate experiments, may be given)",
        )
    nominal = _core.Problem.from_dict({k: v for k, v in d.items() if k != "randomize"})
    task_p = _load("task", task) if task is not None else nominal
    if not task_p.differentiable:
        raise ActiveError(
            "task",
            f"the loop tunes gains on their exact gradient, which controller.type "
            f"{task_p.controller_type} does not have (use the geometric controller)",
        )
    if task_p.dt != nominal.dt:
        raise ActiveError(
            "task",
            f"time_step {task_p.dt:g} s is not the problem's {nominal.dt:g} s (the identified "
            "encoder noise is per tick)",
        )
    return model, nominal, task_p, _track_settings(model, task_p)


def _claim_output(output: str | Path | None, overwrite: bool) -> tuple[Path, Any]:
    """The output directory (a temporary one for ``None``), refused if it holds another run
    and ``overwrite`` is not given; nothing is created or removed yet."""
    if output is None:
        tmp = tempfile.TemporaryDirectory()
        return Path(tmp.name), tmp
    out = Path(output)
    try:
        not_dir = (out.exists() or out.is_symlink()) and not out.is_dir()
    except OSError as e:  # no permission, a name too long
        raise ActiveError("output", f"{out}: cannot use it: {e.strerror or e}") from None
    if not_dir:  # a file, a device (/dev/null), a dangling symbolic link
        raise ActiveError("output", f"{out} exists and is not a directory")
    _refuse_another_run(out, overwrite)
    return out, None


def _refuse_another_run(out: Path, overwrite: bool) -> None:
    """Refuse a directory that holds a run, unless ``overwrite``; with it, refuse one whose
    files are not all an active run's (another tool's outputs are never removed or mixed)."""
    try:
        _refuse(out, overwrite)
    except OSError as e:  # a parent that is a file, no permission, a name too long
        raise ActiveError("output", f"{out}: cannot use it: {e.strerror or e}") from None


def _refuse(out: Path, overwrite: bool) -> None:
    old = [n for n in OUTPUTS if (out / n).exists() or (out / n).is_symlink()]
    if old and not overwrite:
        raise ActiveError(
            "output",
            f"{out} holds another run ({', '.join(old)}): give a new directory, or overwrite "
            "(--overwrite) to replace that run (only the files it wrote are removed)",
        )
    if old and (why := _not_an_active_run(out)):
        raise ActiveError(
            "output",
            f"{out} is not a diffsim active run's directory ({why}): overwrite (--overwrite) "
            "replaces only an active run; give a new directory",
        )


def _head(p: Path, size: int) -> str:
    with p.open("rb") as f:
        return f.read(size).decode("utf-8", errors="replace")


def _not_an_active_run(out: Path) -> str:
    """Why ``out``'s outputs are not those of an active run (``""``: they are)."""
    for name in OUTPUTS:
        p = out / name
        if p.is_symlink():
            return f"{name} is a symbolic link"
        if not p.exists():
            continue
        if name == "experiments":
            if not p.is_dir():
                return f"{name} is not a directory"
        elif not p.is_file():
            return f"{name} is not a regular file"
    tuned, summary, rounds = (out / n for n in ("tuned.yaml", "summary.json", "rounds.csv"))
    if tuned.is_file():
        head = _head(tuned, 200).split("\n", 1)[0]
        if not (head.startswith(_TUNED_HEAD) and "of diffsim active" in head):
            return "its tuned.yaml is not one diffsim active wrote"
    if summary.is_file():
        try:
            if summary.stat().st_size > MAX_SUMMARY_BYTES:
                raise ValueError
            d = json.loads(summary.read_text())
        except (ValueError, UnicodeDecodeError):
            d = None
        if not (isinstance(d, dict) and all(k in d for k in _SUMMARY_KEYS)):
            return "its summary.json is not one diffsim active wrote"
    if rounds.is_file() and not _head(rounds, len(_ROUNDS_HEAD)).startswith(_ROUNDS_HEAD):
        return "its rounds.csv is not one diffsim active wrote"
    if (out / "active.pdf").is_file() and not (tuned.is_file() or summary.is_file()):
        return "an active.pdf without the tuned.yaml or summary.json of its run"
    return ""


@contextlib.contextmanager
def _locked_output(out: Path, overwrite: bool) -> Iterator[None]:
    """``out`` created and held for this run alone: an exclusive lock on its
    :data:`LOCK_FILE` (the system drops it when the process ends, however it ends), and the
    other-run check repeated under it, so that two runs started together never mix."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:  # a parent that is a file, a read-only file system, no permission
        raise ActiveError(
            "output", f"{out}: cannot create the directory: {e.strerror or e}"
        ) from None
    lock = out / LOCK_FILE
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:  # a directory this user cannot write into
            raise ActiveError("output", f"{out}: cannot write into it: {e.strerror or e}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise ActiveError(
                "output",
                f"{out} is being written by another run (pid {holder}): give another directory",
            ) from None
        except OSError as e:  # a file system without locks
            os.close(fd)
            raise ActiveError("output", f"{out}: cannot lock {LOCK_FILE}: {e}") from None
        # The file locked must still be the one at the path (a finishing run unlinks it).
        try:
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        _refuse_another_run(out, overwrite)
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock)
        os.close(fd)


def _clear_run(out: Path) -> None:
    """Remove a previous active run's files from ``out`` (checked to be one's: see
    :func:`_not_an_active_run`), and only those: its four files, under ``experiments/`` the
    files :data:`OWN_EXPERIMENT_FILES` names, and the temporary files a killed run left.
    Anything else (a user's file beside them, in ``experiments/`` too) stays."""
    for p in out.iterdir():
        if (p.name in OUTPUTS[:-1] or _PART.fullmatch(p.name)) and p.is_file():
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
    exp = out / "experiments"
    if exp.is_dir() and not exp.is_symlink():
        for p in exp.iterdir():
            own = OWN_EXPERIMENT_FILES.fullmatch(p.name) or _PART.fullmatch(p.name)
            if own and p.is_file() and not p.is_symlink():
                with contextlib.suppress(FileNotFoundError):
                    p.unlink()


class _Loop:
    """One run of the loop: its settings, its state (belief, gains, the fit so far) and the
    summary. Each step of a round is a method: :meth:`choose`, :meth:`run`,
    :meth:`identify`, :meth:`retune`, :meth:`predict`."""

    def __init__(self, a: dict[str, Any], plant_fn: Any, problems: tuple, out: Path, say: Any):
        self.a = a
        self.plant_fn = plant_fn
        self.model, self.nominal, self.task, self.track = problems
        self.out = out
        self.exp_dir = out / "experiments"
        self.say = say
        self.metric = COSTS[a["cost"]]
        self.t0 = time.perf_counter()
        self.train = training_seeds(a["seed"], a["realizations"])
        self.predict_seeds = np.arange(a["predict_seeds"], dtype=np.uint64) + np.uint64(
            PREDICT_SEED0
        )
        self.truth_seeds = np.arange(a["true_seeds"], dtype=np.uint64) + np.uint64(TRUE_SEED0)
        self.rng = np.random.default_rng([a["seed"], 0xAC71E])
        self.belief = self.nominal
        self.gains: list[float] = []
        self.fitres: dict[str, Any] | None = None
        self.logs: list[Path] = []
        # The experiment each log ran (what the model check's bootstrap simulates).
        self.experiments: list[Path] = []
        # The last finished round's (belief, gains): what tuned.yaml holds, whatever fails later.
        self.done: tuple[Any, list[float]] | None = None
        # The last round whose files were all written (what the output directory holds).
        self.written: int | None = None
        plant, problem, task = a["plant"], a["problem"], a["task"]
        self.summary: dict[str, Any] = {
            "plant": str(plant) if isinstance(plant, str | Path) else type(plant_fn).__name__,
            "problem": str(problem) if isinstance(problem, str | Path) else "problem",
            "task": str(task)
            if isinstance(task, str | Path)
            else ("problem" if task is None else "task"),
            "budget": a["budget"],
            "seed": a["seed"],
            "criterion": a["criterion"],
            "candidates": a["candidates"],
            "parameters": list(PARAMETERS),
            "metric": self.metric,
            "rounds": [],
            "stopped": None,
        }

    # ---- the numbers of a round

    def tune_on(self, belief: Any, start: list[float] | None) -> dict[str, Any]:
        """The gains tuned for the task on ``belief`` (warm-started at ``start``)."""
        a = self.a
        return fit(
            task_on(self.task, belief),
            self.train,
            cost=a["cost"],
            sampler=a["sampler"],
            trials=a["trials"],
            start=start,
            seed=a["seed"],
        )

    def true_cost(self, belief: Any, gains: list[float]) -> dict[str, Any] | None:
        """The deployed controller's cost on the simulated plant (``None`` for other plants),
        with how many of its episodes collided."""
        if not isinstance(self.plant_fn, SimulatedPlant):
            return None
        deployed = self.plant_fn.on(task_on(self.task, belief, gains))
        out = batch_rollout(deployed, None, self.truth_seeds)
        m, lo, hi = mean_ci(out[self.metric][0])
        seeds = self.truth_seeds
        return {
            "mean": m,
            "ci95": [lo, hi],
            "seeds": [int(seeds[0]), int(seeds[-1])],
            "collisions": int(np.count_nonzero(out["collided"][0])),
        }

    def predicted_cost(
        self, belief: Any, gains: list[float], fitres: dict[str, Any] | None
    ) -> dict[str, Any]:
        """The deployed controller's cost on robots drawn from the posterior (on the belief
        alone before any experiment)."""
        deployed = task_on(self.task, belief, gains)
        if fitres is None:
            c = batch_rollout(deployed, None, self.predict_seeds)[self.metric][0]
            return {"mean": float(c.mean()), "std": None, "ci95": None}
        v, cov = _posterior(fitres)
        lo_bound = np.maximum(v * 1e-3, 1e-9)
        draws = self.rng.multivariate_normal(v, cov, size=self.a["posterior_draws"], method="eigh")
        draws = np.maximum(draws, lo_bound)
        base = deployed.to_dict()
        per = []
        for x in draws:
            dd = {**base, **_robot_from(x, deployed)}
            per.append(float(batch_rollout(dd, None, self.predict_seeds)[self.metric][0].mean()))
        per_a = np.array(per)
        return {
            "mean": float(per_a.mean()),
            "std": float(per_a.std(ddof=1)),
            "ci95": [float(np.quantile(per_a, 0.025)), float(np.quantile(per_a, 0.975))],
        }

    # ---- the steps

    def round_zero(self) -> None:
        """The controller tuned on the model alone."""
        self.say("round 0: tuning on the model")
        tuned = self.tune_on(self.nominal, None)
        self.gains = list(tuned["values"])
        self.summary["rounds"].append(
            {
                "round": 0,
                "experiments": 0,
                "experiment": None,
                "estimates": None,
                "noise": None,
                "gains": self.gains,
                "training_cost": tuned["cost"],
                "predicted_cost": self.predicted_cost(self.belief, self.gains, None),
                "predicted_gain": None,
                "true_cost": self.true_cost(self.belief, self.gains),
                "wall_seconds": time.perf_counter() - self.t0,
            }
        )
        self.finish_round()

    def choose(self, k: int) -> dict[str, Any] | None:
        """Round ``k``'s experiment (the ranked candidates and the pick), or ``None`` when
        the stopping rule ends the loop (the reason in the summary)."""
        a = self.a
        self.say(f"round {k}: choosing an experiment")
        dp = _design_problem(self.belief, self.track, self.gains)
        cand_seed = CANDIDATE_SEED0 + a["seed"] * 10_000 + k * 100
        prior = None if self.fitres is None else _of_parameters(self.fitres, "fim")
        # The cost's gradient: the C criterion's weight, and the stopping rule's.
        grad = (
            _cost_gradient(task_on(self.task, self.belief), self.gains, self.train, self.metric)
            if a["criterion"] == "C" or a["stop_below"] is not None
            else None
        )
        random = a["criterion"] == "random"
        ranked = _design.rank(
            dp,
            a["candidates"],
            PARAMETERS,
            "D" if random else a["criterion"],
            cand_seed,
            # random: ranked only to draw the candidates (and, with a gradient, their
            # predicted variances); the pick ignores the ranking.
            1 if random else 2,
            prior,
            grad,
        )
        pick = int(self.rng.integers(a["candidates"])) if random else ranked["order"][0]
        gain_pred = _predicted_gain(ranked, pick, prior, self.summary["rounds"][-1])
        self.summary["rounds"][-1]["predicted_gain"] = gain_pred
        sb = a["stop_below"]
        if sb is not None and gain_pred is not None and gain_pred < sb and prior is not None:
            self.summary["stopped"] = (
                f"round {k}: one more experiment is predicted to lower the cost's "
                f"uncertainty by {100 * gain_pred:.2g} % (< {100 * sb:g} %)"
            )
            return None
        return {"ranked": ranked, "pick": pick}

    def run(self, k: int, choice: dict[str, Any]) -> Path:
        """Round ``k``'s experiment on the plant; returns its log, checked and kept beside
        the experiment file."""
        ranked, pick = choice["ranked"], choice["pick"]
        self.exp_dir.mkdir(exist_ok=True)
        exp_path = self.exp_dir / f"round_{k}.yaml"
        write_text_whole(
            exp_path,
            f"# Experiment of round {k} ({ranked['labels'][pick]}, criterion "
            f"{self.a['criterion']})\n" + ranked["candidates"][pick].to_yaml(),
        )
        choice["file"] = exp_path
        self.say(f"round {k}: running {exp_path.name} on the plant")
        kept = self.exp_dir / f"round_{k}.csv"
        log_path = Path(self.plant_fn(exp_path, kept, k))
        try:
            self._check_against_experiment(k, log_path, exp_path)
        except PlantError as e:  # with what was stopped of the plant's processes, if any
            left = [n for n in getattr(self.plant_fn, "notes", []) if n.startswith(f"round {k}:")]
            if left:
                raise PlantError(f"{e}; {left[-1].removeprefix(f'round {k}: ')}") from e
            raise
        if log_path.resolve() != kept.resolve():
            with replaced_whole(kept) as tmp:
                shutil.copyfile(log_path, tmp)
        self.logs.append(kept)
        self.experiments.append(exp_path)
        return kept

    def identify(self, k: int) -> dict[str, Any]:
        """The robot and sensors identified from every log so far; an
        :class:`UnidentifiedError` when they are not pinned down (unless allowed)."""
        self.say(f"round {k}: identifying from {len(self.logs)} log(s)")
        fitres = self._fit(k, IDENTIFIED)
        if not _fits(fitres) and self.nominal.to_dict()["robot"].get("motor_damping") is None:
            # The model grows where the robot needs it: a second-order motor, kept only if
            # it passes where the first-order one did not.
            self.say(f"round {k}: the first-order motor does not fit; trying a second-order one")
            grown = self._fit(k, GROWN)
            if _fits(grown):
                first = fitres["model_check"]["warning"] or "its parameters not pinned down"
                grown["warnings"] = [
                    f"{MOTOR_DAMPING}: identified (a second-order motor), since the "
                    f"first-order model did not fit: {first}",
                    *grown["warnings"],
                ]
                fitres = grown
        if not fitres["converged"]:  # said with the warnings, so never silent
            fitres["warnings"] = [
                *fitres["warnings"],
                f"the fit did not converge in {fitres['iterations']} iterations: the estimates "
                "are where it stopped",
            ]
        bad = unidentified(fitres)
        why = [f"the logs do not pin down {', '.join(bad)}"] if bad else []
        if not fitres["converged"]:
            why.append("the fit did not converge")
        if why and not fitres["model_check"]["model_fits"]:
            why.append(f"its {fitres['model_check']['warning']}")
        if why and not self.a["allow_unidentified"]:
            self.summary["refused"] = {
                "round": k,
                "parameters": bad,
                "converged": fitres["converged"],
                "model_check": {
                    n: fitres["model_check"][n] for n in ("model_fits", "tests", "warning", "level")
                },
                "warnings": fitres["warnings"],
                "estimates": fitres["estimates"],
            }
            raise UnidentifiedError(
                f"round {k}: the identified model is not deployed: {' and '.join(why)} "
                f"(tuned.yaml stays round {k - 1}'s; allow_unidentified (--allow-unidentified) "
                "deploys it anyway)",
                list(fitres["warnings"]),
            )
        mc = fitres["model_check"]
        if not mc["model_fits"] and not self.a["allow_mismatch"]:
            self.summary["refused"] = {
                "round": k,
                "model_check": {n: mc[n] for n in ("model_fits", "tests", "warning", "level")},
                "warnings": fitres["warnings"],
                "estimates": fitres["estimates"],
            }
            raise MismatchError(
                f"round {k}: the identified model is not deployed: its {mc['warning']} "
                f"(tuned.yaml stays round {k - 1}'s; allow_mismatch (--allow-mismatch) deploys "
                "it anyway)",
                [w for w in fitres["warnings"] if w != mc["warning"]],
            )
        return fitres

    def _check_against_experiment(self, k: int, log: Path, experiment: Path) -> None:
        """The log is one identification reads (:func:`_read_plant_log`) and of this round's
        experiment: its ticks are the experiment's (a partial log is refused; one resampled
        from another step or jittered stamps may differ by a tick), and it is no earlier
        round's log returned again (its information would count twice): a
        :class:`PlantError` naming it otherwise."""
        new, note = _read_plant_log(log, k, self.model.dt)
        for j, old in enumerate(self.logs, start=1):
            before, _ = _read_plant_log(old, k, self.model.dt)
            if before.shape == new.shape and np.array_equal(before, new, equal_nan=True):
                raise PlantError(
                    f"round {k}: the plant's log {log} is round {j}'s log again ({old.name}): "
                    "a driver that returned an old log? (its information would count twice)"
                )
        n = load_problem(experiment).n_ticks
        if abs(len(new) - n) > (note is not None):
            raise PlantError(
                f"round {k}: the plant's log {log} has {len(new)} "
                f"{'ticks once resampled' if note else 'rows'} for an experiment of "
                f"{n} ticks ({experiment.name}): a partial log (the driver stopped early, or "
                "logged at another rate)"
            )

    def _fit(self, k: int, params: tuple[str, ...]) -> dict[str, Any]:
        try:
            return identify(self.nominal, self.logs, params, experiments=self.experiments)
        except ValueError as e:
            raise PlantError(f"round {k}: the logs cannot be identified: {e}") from e

    def retune(self, k: int, fitres: dict[str, Any]) -> dict[str, Any]:
        """The gains tuned on the identified model, warm-started at the last round's; on a
        model of another structure than the last round's (a delay or a second-order motor
        found), from the problem's own gains too, keeping the better (the last round's gains
        may be far from good on it)."""
        before = _structure(self.belief)
        self.fitres = fitres
        self.belief = identified_problem(self.nominal, fitres)
        self.say(f"round {k}: retuning")
        tuned = self.tune_on(self.belief, self.gains)
        if _structure(self.belief) != before:
            fresh = self.tune_on(self.belief, None)
            if fresh["cost"] < tuned["cost"]:
                tuned = fresh
        self.gains = list(tuned["values"])
        return tuned

    def predict(self, k: int, choice: dict[str, Any], log: Path, tuned: dict[str, Any]) -> None:
        """Round ``k``'s predicted (and, on a simulated plant, true) cost, into the summary."""
        ranked, pick, fitres = choice["ranked"], choice["pick"], self.fitres
        assert fitres is not None
        self.summary["rounds"].append(
            {
                "round": k,
                "experiments": k,
                "experiment": {
                    "file": str(choice["file"]),
                    "log": str(log),
                    "label": ranked["labels"][pick],
                    "score": ranked["scores"][pick],
                    "best_score": max(ranked["scores"]),
                },
                "estimates": fitres["estimates"],
                "noise": fitres["noise"],
                "converged": fitres["converged"],
                "warnings": fitres["warnings"],
                "at_bound": fitres["at_bound"],
                "model_check": {
                    "model_fits": fitres["model_check"]["model_fits"],
                    "failed": [
                        n for n, t in fitres["model_check"]["tests"].items() if not t["pass"]
                    ],
                },
                "gains": self.gains,
                "training_cost": tuned["cost"],
                "predicted_cost": self.predicted_cost(self.belief, self.gains, fitres),
                "predicted_gain": None,
                "true_cost": self.true_cost(self.belief, self.gains),
                "wall_seconds": time.perf_counter() - self.t0,
            }
        )
        self.finish_round()

    # ---- outputs

    def finish_round(self) -> None:
        """The round just finished is the one deployed."""
        self.done = (self.belief, self.gains)
        self.write_round_files()

    def write_round_files(self) -> None:
        """The last finished round's controller, the summary and the table, each replaced
        whole."""
        if self.done is None:
            return
        notes = getattr(self.plant_fn, "notes", [])
        if notes:
            self.summary["plant_notes"] = list(notes)
        tuned = task_on(self.task, *self.done)
        last = next(r["round"] for r in reversed(self.summary["rounds"]))
        write_text_whole(
            self.out / "tuned.yaml",
            f"# Deployed controller of round {last} of diffsim active (identified robot and "
            "model, tuned gains)\n" + tuned.to_yaml(),
        )
        self.summary["wall_seconds"] = time.perf_counter() - self.t0
        write_text_whole(self.out / "summary.json", strict_json(self.summary))
        with replaced_whole(self.out / "rounds.csv") as tmp:
            _write_rounds_csv(tmp, self.summary)
        self.written = last

    def finish(self, pdf: bool, error: BaseException | None = None) -> None:
        """On the way out, finished or not: the last finished round's files and the PDF.

        On a run that ``error`` stopped, a failure here (a full disk, a second interrupt) is a
        note on ``error``, which the caller raises. On a finished run, a failure here stops
        it: the summary is written again saying so (as far as it can be) and it is raised."""
        try:
            self.write_round_files()
            if pdf and self.done is not None:
                from diffsim_env.viz.active import write_active_pdf

                with replaced_whole(self.out / "active.pdf") as tmp:
                    write_active_pdf(tmp, self.summary)
        except BaseException as w:
            if error is None:
                self.summary["stopped"] = f"{_why_stopped(w)} (while the final files were written)"
                try:
                    self.write_round_files()
                except BaseException as w2:
                    w.add_note(f"summary.json does not say so: {_why_stopped(w2)}")
                raise
            kept = self.written
            error.add_note(
                f"the final files were not all written ({_why_stopped(w)}); "
                + (
                    f"{self.out} holds round {kept}'s"
                    if kept is not None
                    else f"{self.out} holds no round's"
                )
            )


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
    overwrite: bool = False,
    allow_unidentified: bool = False,
    allow_mismatch: bool = False,
) -> dict[str, Any]:
    """Run the active-learning loop (see the module docstring); returns the summary.

    Every argument is checked before any work starts and before any output is created.

    Args:
        plant: a problem (simulated robot), a command, or a callable (see :func:`make_plant`).
        problem: the starting belief (the nominal robot): a ``kf`` problem without a
            ``randomize:`` section other than ``track``.
        task: what the gains are for (default: ``problem``'s own track).
        budget: most experiments on the plant, in ``[1, MAX_BUDGET]``.
        seed: the loop's seed (candidate tracks, tuning realizations, plant episodes).
        output: directory for ``tuned.yaml``, ``summary.json``, ``rounds.csv``, the
            experiments and their logs, ``active.pdf``; ``None``: a temporary directory
            (nothing kept). One that holds another run is refused (see ``overwrite``).
        criterion: ``C`` (the tuned cost's uncertainty), ``D`` or ``random``.
        candidates: candidate tracks per round, in ``[2, MAX_CANDIDATES]``.
        realizations: the tuning's common random numbers (and the cost gradient's seeds), in
            ``[1, MAX_REALIZATIONS]``.
        trials: the tuner's evaluations per round, in ``[1, MAX_TRIALS]``.
        sampler: the tuner (see :func:`diffsim_env.tune.fit`): the gradient sampler by
            default, the one that wins at equal wall time (scripts/bench_tune.py).
        cost: ``aligned`` or ``legacy``.
        stop_below: stop when one more experiment is predicted to lower the predicted cost's
            standard deviation by less than this fraction of the cost (``None``: never).
        posterior_draws: robots drawn from the posterior for the predicted cost (at most
            ``MAX_POSTERIOR_DRAWS``).
        predict_seeds: seeds per drawn robot of the predicted cost (at most
            ``MAX_PREDICT_SEEDS``).
        true_seeds: seeds of the true cost (simulated plants only; at most
            ``MAX_TRUE_SEEDS``).
        plant_timeout: seconds a plant command may take, finite, at most
            :data:`diffsim_env.plant.MAX_PLANT_TIMEOUT`.
        pdf: write ``active.pdf``.
        overwrite: replace an active run already in ``output`` (the files it wrote are
            removed before this one starts, nothing else) instead of refusing it; a directory
            holding another tool's outputs is refused all the same.
        allow_unidentified: deploy a model whose parameters the logs do not pin down, or whose
            fit did not converge, instead of stopping with :class:`UnidentifiedError`.
        allow_mismatch: deploy a model that fails its model check (the logs are not what it
            would produce: a robot of another structure) instead of stopping with
            :class:`MismatchError`, which names the failed tests and what they suggest.

    Returns:
        the summary written to ``summary.json``: ``rounds`` (``round``, ``experiments``,
        ``experiment``, ``estimates`` (value, std, ci95), ``noise``, ``warnings``,
        ``at_bound``, ``gains``, ``predicted_cost`` (mean, std, ci95), ``predicted_gain``,
        ``true_cost`` (mean, ci95, seeds, collisions)), ``stopped`` (why), ``wall_seconds``;
        ``plant_notes`` where a plant command left processes running.
    """
    a = _check_arguments(dict(locals()))
    problems = _problems(problem, task)
    plant_fn = make_plant(plant, a["plant_timeout"])
    if isinstance(plant_fn, SimulatedPlant):
        plant_fn.seed = a["seed"]
    out, tmp = _claim_output(output, a["overwrite"])
    # Every check passed: from here on, work and outputs.
    try:
        with _locked_output(out, a["overwrite"]) if tmp is None else contextlib.nullcontext():
            return _run_loop(a, plant_fn, problems, out, clear=tmp is None)
    finally:
        if tmp is not None:
            tmp.cleanup()


def _run_loop(
    a: dict[str, Any], plant_fn: Any, problems: Any, out: Path, clear: bool
) -> dict[str, Any]:
    """The loop's rounds into ``out`` (held for this run), the arguments checked."""
    if clear:
        _clear_run(out)
    loop = _Loop(a, plant_fn, problems, out, a["say"])
    k = 0
    try:
        loop.round_zero()
        for k in range(1, a["budget"] + 1):
            choice = loop.choose(k)
            if choice is None:
                break
            log = loop.run(k, choice)
            tuned = loop.retune(k, loop.identify(k))
            loop.predict(k, choice, log, tuned)
    except BaseException as e:
        # What stopped the run wins: the summary says it, and a failure to write the final
        # files is only a note on it (the files of the last finished round stay).
        if not isinstance(e, PlantError | UnidentifiedError) and isinstance(e, Exception):
            e.add_note(f"in round {k}")
        loop.summary["stopped"] = _why_stopped(e)
        loop.finish(a["pdf"], error=e)
        raise
    if loop.summary["stopped"] is None:
        loop.summary["stopped"] = f"budget of {a['budget']} experiment(s) used"
    loop.finish(a["pdf"])
    return loop.summary


def _why_stopped(e: BaseException) -> str:
    """What ``summary.json``'s ``stopped`` says of a run that ``e`` stopped."""
    if isinstance(e, KeyboardInterrupt):
        return "interrupted (Ctrl-C)"
    if isinstance(getattr(e, "signum", None), int):  # the command line's Terminated
        return f"terminated by {e}"
    text = " ".join(str(e).split()) or type(e).__name__
    return text if isinstance(e, PlantError | UnidentifiedError) else f"{type(e).__name__}: {text}"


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


def _read_plant_log(path: Path, round_: int, dt: float) -> tuple[np.ndarray, str | None]:
    """The plant's log as identification reads it (:func:`diffsim_env.identify.experiment`:
    a regular text file within the size limit, the columns it needs, finite numbers, a tick
    without a pose measurement with all three ``meas_*`` NaN; another time step or jittered
    stamps resampled onto ``dt``), and the line saying how it was resampled (``None``: used
    as it is); a :class:`PlantError` naming the round otherwise."""
    from diffsim_env.identify import experiment

    try:
        return experiment(read_log(path, EXPERIMENT_COLUMNS), dt, str(path))
    except LogError as e:
        raise PlantError(f"round {round_}: the plant's log {e}") from e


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
    "MAX_BUDGET",
    "MAX_CANDIDATES",
    "MAX_POSTERIOR_DRAWS",
    "MAX_PREDICT_SEEDS",
    "MAX_REALIZATIONS",
    "MAX_TRIALS",
    "MAX_TRUE_SEEDS",
    "OUTPUTS",
    "PARAMETERS",
    "PLANT_SEED0",
    "ActiveError",
    "CallablePlant",
    "CommandPlant",
    "PlantError",
    "SimulatedPlant",
    "UnidentifiedError",
    "active_tune",
    "make_plant",
    "task_on",
]

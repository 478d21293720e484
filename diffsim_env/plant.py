"""Plants of the active-learning loop: what runs an experiment and returns its log.

A plant is a robot. Three kinds:

- :class:`SimulatedPlant`: a problem file whose robot and ``sensors:`` sections are the hidden
  truth (a simulated robot, for benchmarks and tests).
- :class:`CommandPlant`: a command that drives a real robot, run as ``COMMAND EXPERIMENT.yaml``
  (an absolute path) in a process group of its own (a new session), its standard input closed; the last
  non-empty line it prints on standard output is the path of the log CSV it wrote (relative
  paths are relative to the experiment file's directory when they do not exist as given; one
  that names a file in both places is refused: one of them is stale).
  **The round ends when the command's process exits**, whatever its children do with the
  output they inherited (standard output and error go to files, not pipes). Whatever it left
  running in its process group is then stopped. **Every way the loop stops while the command
  runs** (Ctrl-C, SIGTERM, SIGHUP, an error, the time-out) **stops the command's whole process
  group first**: SIGTERM, then SIGKILL after :data:`PLANT_STOP_GRACE` seconds (at once on a
  second signal), and the loop waits until no process of the group is left (at most
  :data:`KILL_WAIT` seconds after SIGKILL) before it goes on or exits, and says so (the error
  line, or the exception's note).
- :class:`CallablePlant`: a Python callable ``f(experiment_path) -> log_path``.

A plant that fails raises :class:`PlantError` naming the round.
"""

from __future__ import annotations

import contextlib
import os
import shlex
import shutil
import signal
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import diffsim_env._core as _core
from diffsim_env.logs import write_log_csv
from diffsim_env.problem import ProblemLike, load_problem

#: Seconds a plant command may take per experiment (the default of ``--plant-timeout``) and
#: the most it may be given (a day).
PLANT_TIMEOUT = 600.0
MAX_PLANT_TIMEOUT = 86_400.0
#: Seconds a stopped plant command's process group gets between SIGTERM and SIGKILL.
PLANT_STOP_GRACE = 5.0
#: Bytes of a plant command's standard output and error that are read (their ends).
OUTPUT_TAIL_BYTES = 1 << 20
#: Seed of the simulated plant's episodes (``PLANT_SEED0 + seed * 1000 + round``).
PLANT_SEED0 = 22_000_000_000


class PlantError(RuntimeError):
    """A plant that could not run an experiment (names the round)."""


class ActiveError(ValueError):
    """A bad argument of the loop: ``arg`` is its name (``plant``, ``budget``, ...), which the
    command line spells as its flag (``--plant``, ``--budget``)."""

    def __init__(self, arg: str, message: str):
        super().__init__(f"{arg}: {message}")
        self.arg = arg
        self.message = message


# ---------------------------------------------------------------------------------------------
# Process groups


def _group_running(pgid: int) -> list[int]:
    """The pids of group ``pgid`` that still run (zombies, which no longer run, do not count:
    an orphan's zombie waits for a reaper that a container may not have); ``[pgid]`` where
    the system has no ``/proc`` to tell them apart."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return []
    except PermissionError:
        pass  # a process of another user: it runs, /proc says which
    if not os.path.isdir("/proc"):
        return [pgid]
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        # "pid (comm) state ppid pgrp ...": comm may hold spaces and parentheses.
        fields = stat[stat.rindex(")") + 2 :].split()
        if len(fields) > 2 and int(fields[2]) == pgid and fields[0] not in ("Z", "X"):
            pids.append(int(entry))
    return pids


def _kill(pgid: int, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, sig)


#: Seconds to wait for a group after SIGKILL (which cannot be caught: only a process stuck in
#: the kernel, on a hung device say, outlives it).
KILL_WAIT = 10.0
_STOP_SIGNALS = tuple(
    getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n)
)


@contextlib.contextmanager
def _signals_deferred(received: list[int]) -> Iterator[None]:
    """While the group is stopped, Ctrl-C, SIGTERM and SIGHUP only append to ``received``
    (the stop then gives no more grace) instead of raising in the middle of it; a signal the
    process ignores stays ignored. The previous handlers come back afterwards. Only the main
    thread receives signals: elsewhere nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {}
    try:
        for sig in _STOP_SIGNALS:
            if signal.getsignal(sig) is not signal.SIG_IGN:
                old[sig] = signal.signal(sig, lambda signum, _frame: received.append(signum))
        yield
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


def stop_group(
    proc: subprocess.Popen,
    grace: float = PLANT_STOP_GRACE,
    label: str = "",
    resignal: bool = True,
) -> str:
    """Stop every process of ``proc``'s group: SIGTERM, then SIGKILL after ``grace`` seconds
    or at once when a signal comes meanwhile, and wait for the group (at most
    :data:`KILL_WAIT` seconds after SIGKILL); reap ``proc``. Returns what was done, for a
    message (``""`` when nothing was left running), naming any process that outlived SIGKILL.

    No signal interrupts the stop. One that came during it is raised again afterwards, with
    the returned text as its exception's note (prefixed by ``label``), unless ``resignal`` is
    false: the caller is already on its way out with an exception of its own."""
    pgid = proc.pid
    received: list[int] = []
    with _signals_deferred(received):
        done = _stop(proc, pgid, grace, received)
    if received and resignal:
        try:
            signal.raise_signal(received[0])  # the handler it would have met
        except BaseException as e:
            if done:
                e.add_note(f"{label}: {done}" if label else done)
            raise
    return done


def _stop(proc: subprocess.Popen, pgid: int, grace: float, hurry: list[int]) -> str:
    proc.poll()
    if not _group_running(pgid):
        proc.wait()
        return ""
    _kill(pgid, signal.SIGTERM)
    sent = "SIGTERM"
    deadline = time.monotonic() + grace
    while _group_running(pgid):
        if hurry or time.monotonic() > deadline:
            sent = (
                "SIGTERM, then SIGKILL at once on a signal"
                if hurry
                else f"SIGTERM, then SIGKILL after {grace:g} s"
            )
            _kill(pgid, signal.SIGKILL)
            break
        time.sleep(0.01)
        proc.poll()
    end = time.monotonic() + KILL_WAIT
    while (left := _group_running(pgid)) and time.monotonic() < end:
        time.sleep(0.01)
        proc.poll()
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=KILL_WAIT)
    done = f"stopped the plant command's process group {pgid} ({sent})"
    if left:
        pids = ", ".join(map(str, left[:10]))
        done += f"; still running {KILL_WAIT:g} s after SIGKILL: pid {pids} (stuck in the kernel?)"
    return done


def _tail(f: Any, size: int = OUTPUT_TAIL_BYTES) -> str:
    """The last ``size`` bytes of what a plant command wrote into ``f`` (a chatty driver's
    output is never read whole: only its last lines matter)."""
    end = f.seek(0, os.SEEK_END)
    f.seek(max(0, end - size))
    return f.read().decode("utf-8", errors="replace")


# ---------------------------------------------------------------------------------------------
# Plants


class SimulatedPlant:
    """A simulated robot: ``problem``'s robot and ``sensors:`` sections are the truth; the
    experiment's track, controller and estimator are what the loop sends."""

    def __init__(self, problem: ProblemLike):
        try:
            self.problem = load_problem(problem)
        except (ValueError, TypeError, OSError) as e:
            raise ActiveError("plant", str(e).removeprefix("problem: ")) from None
        if self.problem.randomized:
            raise ActiveError(
                "plant", "has a randomize: section; a plant is one robot (give its own problem)"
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
        from diffsim_env.simulator import Simulator

        sim = Simulator(self.on(experiment), seed=PLANT_SEED0 + self.seed * 1000 + round_)
        sim.run()
        write_log_csv(log, sim.log())
        return log


class CommandPlant:
    """A command that drives a real (or any) robot: run as ``COMMAND EXPERIMENT.yaml`` in a
    process group of its own; the last line it prints is the path of the log CSV it wrote.
    See the module docstring for how it is stopped."""

    def __init__(self, command: str, timeout: float = PLANT_TIMEOUT):
        try:
            self.argv = shlex.split(command)
        except ValueError as e:  # an unclosed quotation
            raise ActiveError("plant", f"cannot split the command {command!r}: {e}") from None
        if not self.argv:
            raise ActiveError("plant", "an empty command")
        exe = self.argv[0]
        if shutil.which(exe) is None:
            why = "is not executable" if os.path.exists(exe) else "is not found"
            raise ActiveError(
                "plant", f"the command {exe!r} {why} (give a problem file, or a command that runs)"
            )
        self.timeout = timeout
        #: What happened beside the rounds' results (processes left running and stopped).
        self.notes: list[str] = []

    def __call__(self, experiment: Path, log: Path, round_: int) -> Path:
        # Absolute: a driver that changes directory still finds it (and the log path it
        # prints, if relative to the experiment's directory, is resolved against the same).
        experiment = Path(os.path.abspath(experiment))
        with (
            tempfile.TemporaryFile("w+b") as out,
            tempfile.TemporaryFile("w+b") as err,
        ):
            try:
                proc = subprocess.Popen(
                    [*self.argv, str(experiment)],
                    stdin=subprocess.DEVNULL,
                    stdout=out,
                    stderr=err,
                    start_new_session=True,
                )
            except OSError as e:
                raise PlantError(f"round {round_}: the plant command cannot run: {e}") from None
            label = f"round {round_}"
            try:
                status = proc.wait(timeout=self.timeout)
            except subprocess.TimeoutExpired:
                note = stop_group(proc, label=label)
                raise PlantError(
                    f"{label}: the plant command took longer than {self.timeout:g} s "
                    f"(--plant-timeout); {note}"
                ) from None
            except BaseException as e:  # Ctrl-C, SIGTERM, anything: the robot stops first
                try:
                    note = stop_group(proc, label=label, resignal=False)
                except BaseException:  # a signal before the stop took them over: no grace
                    _kill(proc.pid, signal.SIGKILL)
                    raise
                if note:
                    e.add_note(f"{label}: {note}")
                raise
            # The command exited: whatever it left running in its group is stopped too.
            if left := stop_group(proc, label=label):
                left = f"the plant command exited leaving processes running; {left}"
                self.notes.append(f"{label}: {left}")
            stdout, stderr = _tail(out), _tail(err)
        also = f"; {left}" if left else ""
        if status != 0:
            last = (stderr.strip().splitlines() or ["no output"])[-1]
            what = f"signal {-status}" if status < 0 else f"status {status}"
            raise PlantError(f"{label}: the plant command exited with {what}: {last}{also}")
        lines = [line.strip() for line in stdout.splitlines() if line.strip()]
        if not lines:
            raise PlantError(f"{label}: the plant command printed no log path{also}")
        path = Path(lines[-1])
        if not path.is_absolute():
            beside = experiment.parent / path
            if path.exists() and beside.exists() and not os.path.samefile(path, beside):
                raise PlantError(
                    f"{label}: the log path the plant printed, {str(path)!r}, is relative and "
                    f"names two files: {os.path.abspath(path)} and {beside} (one is stale: "
                    "print an absolute path)"
                )
            if not path.exists():
                path = beside
        return path


class CallablePlant:
    """A Python callable ``f(experiment_path) -> log_path`` (a ``str`` or ``os.PathLike``)."""

    def __init__(self, fn: Callable[[Path], Any]):
        self.fn = fn

    def __call__(self, experiment: Path, log: Path, round_: int) -> Path:
        try:
            out = self.fn(experiment)
        except Exception as e:
            raise PlantError(f"round {round_}: the plant raised {type(e).__name__}: {e}") from e
        if out is None:
            raise PlantError(f"round {round_}: the plant returned no log path")
        if not isinstance(out, str | os.PathLike) or isinstance(out, bytes):
            text = repr(out)
            text = text if len(text) <= 60 else text[:57] + "..."
            raise PlantError(
                f"round {round_}: the plant returned {text} ({type(out).__name__}), not the "
                "path of a log (a str or a pathlib.Path)"
            )
        try:
            return Path(out)
        except Exception as e:  # an os.PathLike whose __fspath__ fails or returns bytes
            raise PlantError(
                f"round {round_}: the plant returned a path-like {type(out).__name__} that is "
                f"not a path ({type(e).__name__}: {e})"
            ) from None


def make_plant(plant: Any, timeout: float = PLANT_TIMEOUT) -> Any:
    """A plant from a problem (file, bundled name, dict or ``Problem``: simulated), a command
    string, or a callable."""
    if isinstance(plant, SimulatedPlant | CommandPlant | CallablePlant):
        return plant
    if isinstance(plant, _core.Problem | dict | Path):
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
        "plant", f"expected a problem file, a command or a callable, got {type(plant).__name__}"
    )


def _is_bundled(name: str) -> bool:
    from diffsim_env.problem import bundled_problems

    return name in bundled_problems()


__all__ = [
    "MAX_PLANT_TIMEOUT",
    "PLANT_STOP_GRACE",
    "PLANT_TIMEOUT",
    "ActiveError",
    "CallablePlant",
    "CommandPlant",
    "PlantError",
    "SimulatedPlant",
    "make_plant",
    "stop_group",
]

"""An example plant command for ``diffsim active --plant``, and the template of a robot's
driver: read the sensors, ``Onboard.step``, send the command, log the row, stop the motors on
SIGTERM. The hardware here is a stand-in robot (:mod:`diffsim_env.plants.standin`, written
apart from diffsim's model); a driver replaces :func:`make_robot` with its own interface (a
``read()`` returning the encoder speeds and the pose measurement or ``None``, a
``write(ur_cmd, ul_cmd)`` sending the wheel commands) and keeps the rest.

    python -m diffsim_env.plants.example EXPERIMENT.yaml [--robot HIDDEN.yaml] [--seed N]
        [--realtime] [--delay-ms MS] [--motor FREQ,DAMPING] [--deadzone FRACTION]
        [--slip-per-speed S] [--wheel-scale R,L] [--pose-rate HZ] [--pose-latency-ms MS]

The contract (``docs/plant.md``):

- It is run as ``COMMAND EXPERIMENT.yaml``, in a process group of its own, standard input
  closed. The experiment is a problem file: the track to drive (start, waypoints, goal,
  planner time), the controller with its gains, the estimator's model: all that
  ``Onboard(EXPERIMENT.yaml)`` runs.
- It drives the track and writes a log CSV with the columns ``t, ur_cmd, ul_cmd, ur_hat,
  ul_hat, meas_x, meas_y, meas_theta`` (one row per tick of ``time_step``; the measurement NaN
  on a tick without one), then prints the log's path as the **last line** of its standard
  output and exits with status 0. Anything else it prints before is ignored; its standard
  error's last line is quoted if it exits with another status.
- It is stopped with SIGTERM to its process group (Ctrl-C or SIGTERM to diffsim, an error,
  ``--plant-timeout``), and SIGKILL 5 s later if anything of the group still runs. On SIGTERM
  it must stop the motors at once: here the handler sets a flag that the tick loop reads, and
  the loop commands zero wheel speeds and exits with status 143.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from diffsim_env.plants.standin import StandinRobot

#: The columns ``diffsim identify`` reads (a real robot records these; more are allowed).
COLUMNS = ("t", "ur_cmd", "ul_cmd", "ur_hat", "ul_hat", "meas_x", "meas_y", "meas_theta")
#: The stand-in robot's settings and the flags that give them.
FLAGS = {
    "delay_ms": "--delay-ms",
    "motor": "--motor",
    "deadzone": "--deadzone",
    "slip_per_speed": "--slip-per-speed",
    "wheel_scale": "--wheel-scale",
    "pose_rate_hz": "--pose-rate",
    "pose_latency_ms": "--pose-latency-ms",
    "seed": "--seed",
}
#: Exit status after SIGTERM (128 + 15).
SIGTERM_STATUS = 143

stop_requested = False


def _on_sigterm(signum: int, _frame: Any) -> None:
    global stop_requested
    stop_requested = True


class StoppedError(Exception):
    """SIGTERM came: the motors were stopped."""


class SettingError(ValueError):
    """A bad setting of the stand-in robot: ``arg`` is its name (``delay_ms``, ...)."""

    def __init__(self, arg: str, message: str):
        super().__init__(f"{arg}: {message}")
        self.arg = arg
        self.message = message


@dataclass
class DriveResult:
    """What one drive did: the log written, the ticks driven, and in real time the missed
    deadlines and each tick's ``Onboard.step`` latency (seconds)."""

    log: Path
    ticks: int
    realtime: bool
    missed: int = 0
    step_s: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def summary(self) -> str:
        """One line: ticks, missed deadlines, the step's median, p99 and worst latency."""
        us = self.step_s * 1e6
        lat = (
            f"Onboard.step median {np.median(us):.0f} us, p99 {np.percentile(us, 99):.0f} us, "
            f"worst {us.max():.0f} us"
            if len(us)
            else "no step"
        )
        mode = (
            f"real time, {self.missed} missed deadline(s)"
            if self.realtime
            else "as fast as it runs"
        )
        return f"{self.ticks} ticks ({mode}); {lat}"


def make_robot(problem: dict[str, Any], seed: int, **settings: Any) -> StandinRobot:
    """The robot's hardware interface. **A driver replaces this**: return an object whose
    ``read()`` gives ``((ur_hat, ul_hat), measurement)`` of the current tick (encoder speeds
    in rad/s over the last tick; the pose ``(x, y, theta)`` or ``None`` when no new one came)
    and whose ``write(ur_cmd, ul_cmd)`` sends the wheel speeds (rad/s) to the motor
    controller. Here: the stand-in robot of ``problem`` (its body, sensors and start)."""
    return StandinRobot(problem, seed=seed, **settings)


def robot_problem(experiment: Any, robot: Path | None) -> dict[str, Any]:
    """The stand-in's problem: the experiment's, on ``robot``'s body and true sensor noise
    (its ``robot:`` section and ``sensors:`` or, without one, its estimator's noise)."""
    from diffsim_env import load_problem

    d = experiment.to_dict()
    if robot is not None:
        hidden = load_problem(robot)
        d["robot"] = hidden.to_dict()["robot"]
        d["sensors"] = dict(hidden.sensor_noise)
    return d


def drive(
    experiment: Path | Any,
    log: Path,
    robot: Path | None = None,
    realtime: bool = False,
    *,
    seed: int = 0,
    **settings: Any,
) -> DriveResult:
    """Drive ``experiment`` (a problem file, or anything ``Onboard`` takes) on the robot and
    write its log to ``log``. ``settings`` are the stand-in robot's (``delay_ms=20``, ...).

    With ``realtime``, tick ``k`` starts at ``t0 + k dt`` on the monotonic clock; a tick that
    ends after ``t0 + (k + 1) dt`` is a missed deadline, and the schedule then restarts from
    the late tick (no burst of ticks to catch up). Whatever ends the loop early, the motors
    are stopped first; after SIGTERM it raises :class:`StoppedError`. A bad setting of the
    stand-in raises :class:`SettingError` before anything moves."""
    from diffsim_env import load_problem

    exp = load_problem(experiment)
    try:
        hw = make_robot(robot_problem(exp, robot), seed, **settings)
    except (TypeError, ValueError) as e:
        arg, _, message = str(e).partition(": ")
        if arg not in FLAGS:
            raise
        raise SettingError(arg, message) from e
    from diffsim_env import Onboard

    onboard = Onboard(exp, log=False)  # the plant keeps its own log
    dt, n = exp.dt, onboard.n_ticks
    # Lines before the last are ignored by diffsim: say what is happening.
    name = Path(experiment).name if isinstance(experiment, str | Path) else "the experiment"
    print(f"driving {name}: {n} ticks on {hw!r}", flush=True)
    rows = np.full((n, len(COLUMNS)), np.nan)
    step_s = np.zeros(n)
    missed, k = 0, 0
    start = time.monotonic()
    try:
        while not onboard.done:
            if realtime:
                release = start + k * dt
                if (wait := release - time.monotonic()) > 0:
                    time.sleep(wait)
            if stop_requested:
                raise StoppedError
            # 1. read the sensors of tick k
            encoders, measurement = hw.read()
            # 2. the onboard step: filter, reference sample of t = k dt, law
            t0 = time.perf_counter()
            ur, ul = onboard.step(encoders, measurement)
            step_s[k] = time.perf_counter() - t0
            # 3. send the command
            hw.write(ur, ul)
            # 4. log the row: the command as sent, the readings it was computed from
            rows[k, :5] = (k * dt, ur, ul, encoders[0], encoders[1])
            if measurement is not None:
                rows[k, 5:] = measurement
            k += 1
            if realtime and time.monotonic() > start + k * dt:
                missed += 1
                start = time.monotonic() - k * dt  # the next tick starts now
    except BaseException:
        hw.write(0.0, 0.0)  # whatever stopped the loop, the motors stop first
        raise
    hw.write(0.0, 0.0)  # the track is driven: hold still
    np.savetxt(log, rows[:k], delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.17g")
    return DriveResult(log, k, realtime, missed, step_s[:k])


def _pair(text: str) -> tuple[float, float]:
    """``"A,B"`` as two floats (for argparse)."""
    parts = text.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"expected two numbers A,B, got {text!r}")
    try:
        return (float(parts[0]), float(parts[1]))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two numbers A,B, got {text!r}") from None


def parser() -> argparse.ArgumentParser:
    """The command line."""
    ap = argparse.ArgumentParser(
        prog="python -m diffsim_env.plants.example",
        description="Drive an experiment of diffsim active on a stand-in robot through Onboard.",
    )
    ap.add_argument("experiment", type=Path, help="the experiment diffsim active wrote")
    ap.add_argument(
        "--robot", type=Path, help="problem file of the stand-in robot's body and sensors"
    )
    ap.add_argument(
        "--seed", type=int, default=0, help="seed of the stand-in robot (slip, sensor noise)"
    )
    ap.add_argument(
        "--realtime",
        action="store_true",
        help="one tick per time_step of wall time (a monotonic deadline schedule); the missed "
        "deadlines and Onboard.step's latency go to stderr",
    )
    g = ap.add_argument_group("the stand-in robot's structure (each off by default)")
    g.add_argument("--delay-ms", type=float, default=0.0, help="actuation delay (whole ticks)")
    g.add_argument(
        "--motor", type=_pair, metavar="FREQ,DAMPING", help="second-order motor (Hz, ratio)"
    )
    g.add_argument(
        "--deadzone", type=float, default=0.0, help="fraction of max_wheel_speed giving 0"
    )
    g.add_argument(
        "--slip-per-speed", type=float, default=0.0, help="slip half-width added per rad/s"
    )
    g.add_argument(
        "--wheel-scale", type=_pair, default=(1.0, 1.0), metavar="R,L", help="wheel radius factors"
    )
    g.add_argument("--pose-rate", type=float, metavar="HZ", help="pose sensor rate")
    g.add_argument("--pose-latency-ms", type=float, default=0.0, help="pose sensor latency")
    return ap


def main(argv: list[str] | None = None) -> int:
    """Run the plant command: the log's path is the last line of standard output."""
    ap = parser()
    args = ap.parse_args(argv)
    signal.signal(signal.SIGTERM, _on_sigterm)
    log = args.experiment.with_name(args.experiment.stem + "_robot.csv")
    settings = {
        "delay_ms": args.delay_ms,
        "motor": args.motor,
        "deadzone": args.deadzone,
        "slip_per_speed": args.slip_per_speed,
        "wheel_scale": args.wheel_scale,
        "pose_rate_hz": args.pose_rate,
        "pose_latency_ms": args.pose_latency_ms,
    }
    try:
        result = drive(args.experiment, log, args.robot, args.realtime, seed=args.seed, **settings)
    except SettingError as e:  # before anything moved
        ap.error(f"{FLAGS.get(e.arg, e.arg)}: {e.message}")
    except StoppedError:
        print("stopped by SIGTERM: motors at zero", file=sys.stderr)
        return SIGTERM_STATUS
    if args.realtime:
        print(f"realtime: {result.summary()}", file=sys.stderr)
    print(log.resolve())  # the last line: the log's path
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

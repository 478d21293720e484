"""An example plant command for ``diffsim active --plant``: the contract, with a simulated robot
standing in for the hardware. Start a real robot's driver from it: replace :func:`robot_step`
(send the wheel commands, read the encoders and the pose measurement) and keep the rest.

    python -m diffsim_env.plants.example EXPERIMENT.yaml [--robot HIDDEN.yaml] [--realtime]

The contract (``docs/plant.md``):

- It is run as ``COMMAND EXPERIMENT.yaml``, in a process group of its own, standard input
  closed. The experiment is a problem file: the track to drive (start, waypoints, goal,
  planner time), the controller with its gains, the estimator's model.
- It drives the track and writes a log CSV with at least the columns ``t, ur_cmd, ul_cmd,
  ur_hat, ul_hat, meas_x, meas_y, meas_theta`` (one row per tick of ``time_step``), then
  prints the log's path as the **last line** of its standard output and exits with status 0.
  Anything else it prints before is ignored; its standard error's last line is quoted if it
  exits with another status.
- It is stopped with SIGTERM to its process group (Ctrl-C or SIGTERM to diffsim, an error,
  ``--plant-timeout``), and SIGKILL 5 s later if anything of the group still runs. On SIGTERM
  it must stop the motors at once: here the handler sets a flag that the tick loop reads, and
  the loop commands zero wheel speeds and exits.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

#: The columns ``diffsim identify`` reads (a real robot records these; more are allowed).
COLUMNS = ("t", "ur_cmd", "ul_cmd", "ur_hat", "ul_hat", "meas_x", "meas_y", "meas_theta")

stop_requested = False


def _on_sigterm(signum: int, _frame: Any) -> None:
    global stop_requested
    stop_requested = True


def robot_step(sim: Any, command: tuple[float, float] | None) -> dict[str, float]:
    """One tick on the robot: send ``command`` (wheel speeds in rad/s; ``None``: the
    experiment's controller decides, here inside the simulator), return what was recorded.
    A real driver sends the command to the motor controller and reads the encoders and the
    pose measurement (motion capture, a marker, ...) here."""
    r = sim.tick(command)
    return {c: float(r[c]) for c in COLUMNS}


def drive(experiment: Path, log: Path, robot: Path | None, realtime: bool) -> Path:
    """Drive ``experiment`` and write its log to ``log``; stops early (motors at zero) on
    SIGTERM."""
    from diffsim_env import Simulator, load_problem

    exp = load_problem(experiment)
    if robot is not None:
        # The stand-in robot: the experiment's track, controller and estimator on the
        # hidden robot's body and sensors.
        d, hidden = exp.to_dict(), load_problem(robot).to_dict()
        d["robot"] = hidden["robot"]
        if "sensors" in hidden:
            d["sensors"] = hidden["sensors"]
        exp = load_problem(d)
    sim = Simulator(exp, seed=0, log=False)
    # Lines before the last are ignored by diffsim: say what is happening.
    print(f"driving {experiment.name}: {sim.n_ticks} ticks", flush=True)
    rows = []
    while not sim.done:
        if stop_requested:
            robot_step(sim, (0.0, 0.0))  # stop the motors, then leave
            print("stopped by SIGTERM: motors at zero", file=sys.stderr)
            sys.exit(143)
        row = robot_step(sim, None)
        rows.append([row[c] for c in COLUMNS])
        if realtime:
            time.sleep(exp.dt)
    np.savetxt(log, np.array(rows), delimiter=",", header=",".join(COLUMNS), comments="")
    return log


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("experiment", type=Path, help="the experiment diffsim active wrote")
    ap.add_argument("--robot", type=Path, help="problem file of the stand-in robot")
    ap.add_argument("--realtime", action="store_true", help="one tick per time_step of wall time")
    args = ap.parse_args(argv)
    signal.signal(signal.SIGTERM, _on_sigterm)
    log = args.experiment.with_name(args.experiment.stem + "_robot.csv")
    drive(args.experiment, log, args.robot, args.realtime)
    print(log.resolve())  # the last line: the log's path
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Logs a robot records, put onto the problem's time step: one resampling for a CSV log whose
time column jitters or has another step and for the topics of a ROS 2 bag.

The grid is ``t_k = t_0 + k dt`` from the first command (``t_0``, the first row of a CSV log).
What lands on it (``docs/identification.md``, "Logs a robot records"):

- the **commands** are held (zero-order hold): tick ``k`` gets the last command stamped at or
  before ``t_k + dt/2``, so a command stamped up to half a tick late (a jittered stamp, a
  driver's latency) is still the command of its own tick;
- the **wheel speeds** are interpolated linearly (held for at most half a tick past their
  first and last sample);
- the **poses** are interpolated linearly, the heading unwrapped before and wrapped to
  ``[-pi, pi)`` after; a tick with no pose sample within half a tick gets NaN ``meas_*``
  (predicted only), never an invented pose.

Refused, each a :class:`~diffsim_env.identify.LogError` naming the log and the place (a row
from 1, or a message of a topic): time that does not increase, a gap of more than
:data:`MAX_GAP_TICKS` ticks in the commands or the wheel speeds, wheel speeds that start more
than half a tick after the first command, fewer than 3 ticks on the grid.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from diffsim_env import _core
from diffsim_env.logs import LogError

#: The longest gap between two samples of the commands or of the wheel speeds that resampling
#: bridges, in ticks of the problem's time step (5 ticks, 50 ms at 100 Hz). A longer one is
#: an error: the signals in between would be invented. Poses may have longer gaps (a pose
#: sensor slower than the control loop, dropped frames): those ticks are predicted only.
MAX_GAP_TICKS = 5
#: A log whose every step is the problem's ``time_step`` within this relative tolerance (or
#: 1 ns) is used as it is, never resampled: its results are those of an exact log bit for bit.
STEP_RTOL = 1e-6


@dataclass
class Stream:
    """One signal as recorded: sample times (s, ``t = 0`` at the first command), values
    ``(n, m)``, what it is (``"commands"``, ``"wheel speeds"``, ``"poses"``) and where its
    ``i``-th sample is, for messages (``"row 5"``, ``"message 5 of /cmd"``)."""

    t: np.ndarray
    values: np.ndarray
    what: str
    where: Callable[[int], str]


def check_increasing(s: Stream, name: str) -> None:
    """Sample times that are finite and strictly increasing, else a LogError naming the
    sample."""
    bad = ~np.isfinite(s.t)
    if bad.any():
        i = int(np.argmax(bad))
        raise LogError(f"{name}: {s.where(i)}: the time {s.t[i]} is not a finite number")
    steps = np.diff(s.t)
    if (steps <= 0).any():
        i = int(np.argmax(steps <= 0))
        how = "repeats the time of" if steps[i] == 0 else "goes back in time from"
        raise LogError(
            f"{name}: {s.where(i + 1)} {how} {s.where(i)} (t = {s.t[i + 1]:.9g} s after "
            f"{s.t[i]:.9g} s): the {s.what}' time must increase"
        )


def step_summary(t: np.ndarray) -> str:
    """``"0.01 s median, 0.0071 to 0.0129 s"``: a signal's measured step and its jitter."""
    steps = np.diff(t)
    return f"{np.median(steps):.6g} s median, {steps.min():.6g} to {steps.max():.6g} s"


def _check_gaps(s: Stream, dt: float, name: str) -> None:
    steps = np.diff(s.t)
    limit = MAX_GAP_TICKS * dt * (1 + 1e-9)
    if len(steps) and np.median(steps) > limit:
        raise LogError(
            f"{name}: the {s.what} come every {np.median(steps):.6g} s (median), more than "
            f"{MAX_GAP_TICKS} ticks of the problem's time_step {dt:.6g} s: resampling would "
            "invent the signal between samples (record at the control rate)"
        )
    if (steps > limit).any():
        i = int(np.argmax(steps > limit))
        raise LogError(
            f"{name}: a gap of {steps[i]:.6g} s ({steps[i] / dt:.3g} ticks) in the {s.what} "
            f"between {s.where(i)} and {s.where(i + 1)} (t = {s.t[i]:.6g} to "
            f"{s.t[i + 1]:.6g} s): at most {MAX_GAP_TICKS} ticks of the problem's time_step "
            f"{dt:.6g} s are bridged"
        )


def resample(
    commands: Stream, wheels: Stream, poses: Stream, dt: float, name: str
) -> tuple[dict[str, np.ndarray], str]:
    """The experiment's columns (``t, ur_cmd, ul_cmd, ur_hat, ul_hat, meas_*``) on the grid
    ``t_k = k dt`` from the first command, and one line saying what was done.

    ``commands`` and ``wheels`` have values ``(n, 2)`` (right, left; rad/s), ``poses``
    ``(n, 3)`` (x, y, heading; it may be empty). Their times are seconds from the first
    command (``commands.t[0] == 0``)."""
    for s in (commands, wheels, poses):
        check_increasing(s, name)
    for s in (commands, wheels):
        if len(s.t) < 2:
            raise LogError(f"{name}: {len(s.t)} sample(s) of the {s.what}: needs at least 2")
        _check_gaps(s, dt, name)
    t0 = commands.t[0]
    half = 0.5 * dt * (1 + 1e-9)
    if wheels.t[0] > t0 + half:
        raise LogError(
            f"{name}: the wheel speeds start {wheels.t[0] - t0:.6g} s after the first command "
            f"({wheels.where(0)}): they must start with the commands (within half a tick, "
            f"{dt / 2:.6g} s)"
        )
    end = min(commands.t[-1], wheels.t[-1]) + half
    n = int(np.floor((end - t0) / dt)) + 1
    if n < 3:
        raise LogError(
            f"{name}: {n} tick(s) of the problem's time_step {dt:.6g} s after resampling "
            "(the commands and wheel speeds overlap too briefly): needs at least 3"
        )
    grid = t0 + dt * np.arange(n)
    # The command in force at each tick: the last one stamped before the tick's middle.
    held = np.searchsorted(commands.t, grid + half, side="right") - 1
    cmd = commands.values[held]
    enc = np.column_stack([np.interp(grid, wheels.t, wheels.values[:, j]) for j in range(2)])
    meas = np.full((n, 3), np.nan)
    if len(poses.t):
        j = np.searchsorted(poses.t, grid)
        before = np.abs(grid - poses.t[np.clip(j - 1, 0, len(poses.t) - 1)])
        after = np.abs(poses.t[np.clip(j, 0, len(poses.t) - 1)] - grid)
        near = np.minimum(before, after) <= half
        heading = np.unwrap(poses.values[:, 2])
        for c, v in enumerate((poses.values[:, 0], poses.values[:, 1], heading)):
            meas[near, c] = np.interp(grid[near], poses.t, v)
        meas[near, 2] = _core.wrap_angle(meas[near, 2])  # the core's one wrap
    cols = {
        "t": dt * np.arange(n),
        "ur_cmd": cmd[:, 0],
        "ul_cmd": cmd[:, 1],
        "ur_hat": enc[:, 0],
        "ul_hat": enc[:, 1],
        "meas_x": meas[:, 0],
        "meas_y": meas[:, 1],
        "meas_theta": meas[:, 2],
    }
    unmeasured = int(np.isnan(meas[:, 0]).sum())
    what = (
        f"{n} ticks (commands held, wheel speeds and poses interpolated"
        + (
            f"; {unmeasured} ticks without a pose within half a tick predicted only"
            if unmeasured
            else ""
        )
        + ")"
    )
    return cols, what
